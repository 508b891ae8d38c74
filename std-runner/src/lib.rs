//! confluent: the std side of the simulator: buffers, input and output, the CLI.

pub mod analyze;
pub mod cli;
pub mod cluster;
pub mod config;
pub mod forces;
pub mod io;
pub mod output;
pub mod run;
pub mod simulation;
pub mod substrate;
pub mod sweep;
pub mod tissue;

pub use tissue::Tissue;
