//! Process-level integration tests of the pendulum rig on real SocketCAN (vcan0 / vcan1).
//!
//! This library holds the helpers of the suite in `tests/vcan.rs`: a fresh directory and the
//! buses to itself for each test ([`TestDir`], [`bus_lock`]), child processes that are always
//! reaped and whose output is kept ([`process::Proc`]), candump recording every bus for the whole
//! test ([`capture::Candump`]) and a reader of its logs ([`candump::Log`]), the rig's frames
//! decoded independently of the programs under test ([`canopen`], [`cycles`]), the whole rig as
//! separate processes ([`rig::Rig`]), and the lookup of the programs under test ([`env`]).
//!
//! The suite needs vcan0 and vcan1, which a kernel without SocketCAN cannot give: it is not part
//! of `cargo test --workspace`. `vcan-tests/run` builds it and runs it where vcan exists, booting
//! a kernel that has it under qemu when the running one does not. Run anywhere else, it fails
//! loudly; it never skips.

pub mod candump;
pub mod canopen;
pub mod capture;
pub mod configs;
pub mod cycles;
pub mod env;
pub mod gateway;
pub mod iface;
pub mod process;
pub mod rig;
pub mod testdir;

pub use testdir::{TestDir, bus_lock};
