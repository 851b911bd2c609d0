//! The simulated rig's subcommands: `sim` and `study`.

pub mod sim;
pub mod study;
