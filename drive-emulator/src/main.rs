//! The `drive-emulator` binary: the rig's CiA 402 drive and its plant on SocketCAN.
//!
//! `drive-emulator --iface vcan0 --plant-link vcan1 [--config F]` runs the drive until SIGINT
//! or SIGTERM (it disables the axis first); `drive-emulator print-config [--config F]` prints
//! the effective configuration. Exit codes: 0 success, 1 runtime failure, 2 bad usage or
//! configuration (with a one-line reason on stderr that names the offending value).

use std::process::ExitCode;

use emulator::Program;

fn main() -> ExitCode {
    emulator::main(
        Program {
            name: "drive-emulator",
            about: "CiA 402 servo drive emulator with the pendulum plant (cart or rotary)",
        },
        drive_emulator::node,
    )
}
