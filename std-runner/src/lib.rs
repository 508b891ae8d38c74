//! confluent: the std side of the simulator: buffers, input and output, the CLI.

pub mod tissue;

pub use tissue::Tissue;
