//! The CiA 402 drive emulator: a servo drive on the control bus and the plant it moves.
//!
//! A CANopen drive node around the physics of both lab systems (the `plant` crate: document
//! 000's cart pendulum on a velocity servo, document 001's rotary pendulum on a DC motor), which
//! a controller commands exactly as it would command real hardware. The drive
//! also publishes the true plant state on the emulation-only plant link so that the encoder
//! emulator and recordings see ground truth.
//!
//! Pure code (physics, the node's state machine) never reads a clock and never does I/O; the
//! emulators' shell (`emulator`) runs the node on the buses.
#![deny(unsafe_code)]

pub mod node;
pub mod od;
pub mod run;

pub use emulator::NodeOutput;
pub use node::{DriveCounters, DriveNode};
pub use od::{DriveDictionary, DriveSetup};
pub use run::{DriveReport, MAX_PHYSICS_RATE_HZ, control_filters, node, validate};
