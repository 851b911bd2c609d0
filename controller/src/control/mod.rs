//! The balancing loop's pure parts: estimation, control law, references, supervision, the
//! CiA 402 enable sequence, and the control step that runs them once per cycle.
//!
//! Nothing here reads a clock or does I/O; the node loop passes samples and times in.

pub mod enable;
pub mod estimator;
pub mod law;
pub mod reference;
pub mod step;
pub mod supervisor;
pub mod swing_up;
