//! CANopen master and balancing loop for inverted pendulums.
//!
//! The library behind the `controller` program's work on a real bus: boot and configuration of
//! the nodes, the control loop (estimation, law, supervision) and its telemetry, and the
//! subcommands that need no simulated rig ([`cli`]: design, run, probe, timing). It never links
//! an emulator: the simulated rig (the `sim` crate) sits above it.

pub mod cli;
pub mod commission;
pub mod control;
pub mod description;
pub mod identify;
pub mod master;
pub mod node;
pub mod plan;
pub mod plot;
pub mod scan;
pub mod telemetry;
