//! The CANopen slave core shared by the drive and encoder emulators.
//!
//! This crate owns what every CiA 301 slave of the rig does the same way: the object
//! dictionary model ([`od`]: scalars and byte strings), the SDO server, expedited and
//! segmented, with the standard abort codes ([`sdo`]), the NMT slave state machine, the heartbeat producer and consumer
//! ([`heartbeat`]), PDOs driven by their mapping parameters ([`pdo`]) and EMCY production,
//! tied together by [`Slave`].
//!
//! It is pure code: it never reads a clock and never does I/O. Time is a [`Duration`]
//! argument (since any fixed epoch, e.g. the node's start), frames go in and come out through
//! [`embedded_can::Frame`], and what the application must act on comes out as [`Event`]s.
//! Bad frames are counted and ignored, never a panic.
//!
//! [`Duration`]: std::time::Duration

#![deny(unsafe_code)]

pub mod comm;
pub mod heartbeat;
mod node;
pub mod od;
pub mod pdo;
pub mod sdo;

pub use comm::{CommunicationConfig, Identity, insert_communication_objects};
pub use node::{Disposition, Event, Events, Slave, SlaveCounters, SlaveOutput, Written};
pub use od::{Access, DataType, Dictionary, Entry, ObjectDictionary, OdError, Slot, Value};
pub use protocol::heartbeat::{NmtState, Reset};
