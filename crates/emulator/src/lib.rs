//! The emulators' shell: everything the drive emulator and the encoder emulator share around
//! their pure node logic.
//!
//! - [`Node`] — the one interface both emulators implement: boot, handle a frame, poll the
//!   timers, the next deadline, shut down; time is an argument, and every call appends what it
//!   produced to one [`NodeOutput`] (control-bus frames, plant-link states, events).
//! - [`serve`] — the one node loop over the control bus and the plant link: receive filters,
//!   the time base, timers, frames in timestamp order, sends with throttled warnings, the
//!   [`ServeSummary`] at exit, [`RunError`] when a bus fails for good.
//! - [`truth`] — how the true plant state reaches the encoders: the plant link between
//!   processes, or an explicit in-process handle that the simulated rig wires between the
//!   drive and the encoders ([`truth::SamplingHub`]).
//! - [`program`] — the program around a node: command line, configuration, the SocketCAN
//!   buses, SIGINT/SIGTERM, tracing, exit codes.
//! - [`rigs`] — several rigs' nodes in one process ([`Rigs`]): rig block `k` on its own
//!   node IDs, COB-IDs and plant-link ID, each node seeing the buses as if it were alone.
//! - [`testing`] — a node served on fresh simulated buses, for the emulators' tests.
//!
//! The shell never interprets CANopen and never models the plant: that is the nodes' part.
//! Only [`serve`], [`program`] and [`testing`] touch tokio and the buses.

#![deny(unsafe_code)]

mod node;
pub mod program;
pub mod rigs;
mod serve;
pub mod testing;
pub mod truth;

pub use node::{LogEvent, Node, NodeOutput};
pub use program::{Program, main};
pub use rigs::{Rigs, RigsReport, rig_config};
pub use serve::{RunError, SEND_WARNING_INTERVAL, SendWarnings, ServeSummary, serve};
pub use truth::TruthSource;
