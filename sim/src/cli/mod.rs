//! The simulated rig's subcommands: `sim`, `study`, and `identify` (on a real bus or on the
//! simulated rig).

pub mod identify;
pub mod sim;
pub mod study;
