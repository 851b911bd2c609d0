//! CiA 406 encoder emulator: the rig's cart (or arm) encoder and pendulum encoder.
//!
//! Two CANopen nodes in one process stand in for the encoder hardware. They sample the true
//! plant state the drive emulator publishes (on the plant link, or in the simulated rig through
//! the shell's sampling hub), count like incremental encoders (relative to the power-on
//! position, floor to the count grid, rotary wrap-around at the total measuring range, preset
//! 0x6003), add seeded Gaussian noise and the scripted sensor faults, and send the position
//! value (0x6004) in TPDO1 on each SYNC — or on their own cyclic timer (0x6200).
//!
//! The node logic ([`Emulator`], [`EncoderNode`]) is pure: it never reads a clock and never
//! does I/O; receive times and frames are its arguments. The emulators' shell (`emulator`)
//! runs it on the buses. The encoders never read the drive's clock: positions are
//! extrapolated from the receive time of the plant state to the receive time of the SYNC.

#![deny(unsafe_code)]

pub mod counter;
pub mod emulator;
pub mod faults;
pub mod node;
mod run;
pub mod setup;

pub use counter::{Counter, Scale};
pub use emulator::{Emulator, EncoderCounters};
pub use node::EncoderNode;
pub use run::{EncoderReport, control_filters, node};
pub use setup::{EncoderSetup, Setup};
