//! confluent: the std side of the simulator: buffers, input and output, the CLI.

pub mod analyze;
pub mod bench;
pub mod cli;
pub mod cluster;
pub mod config;
pub mod figures;
pub mod forces;
pub mod gsd;
pub mod interrupt;
pub mod io;
pub mod movie;
pub mod output;
pub mod pages;
pub mod plot;
pub mod reproduce;
pub mod run;
pub mod simulation;
pub mod substrate;
pub mod sweep;
pub mod threads;
pub mod tissue;
pub mod trajectory;

pub use tissue::Tissue;
