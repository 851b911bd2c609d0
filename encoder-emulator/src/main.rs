//! The `encoder-emulator` binary: the rig's two CiA 406 encoders on SocketCAN.
//!
//! `encoder-emulator --iface vcan0 --plant-link vcan1 [--config F]` runs them until SIGINT or
//! SIGTERM; `encoder-emulator print-config [--config F]` prints the effective configuration.
//! Exit codes: 0 success, 1 runtime failure, 2 bad usage or configuration (with a one-line
//! reason on stderr that names the offending value).

use std::process::ExitCode;

use emulator::Program;

fn main() -> ExitCode {
    emulator::main(
        Program {
            name: "encoder-emulator",
            about: "CiA 406 encoder emulator: cart (or arm) and pendulum encoders",
        },
        encoder_emulator::node,
    )
}
