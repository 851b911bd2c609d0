//! Where the programs under test and the tools are.
//!
//! `vcan-tests/run` builds the rig's binaries and points `PENDULUM_BIN_DIR` at them; without it
//! the workspace's `target/release` is used. can-utils (candump, cansend, cangen) come from
//! `PATH`. A missing program fails the test with a message that says how to get it: the suite
//! never skips.

use std::path::{Path, PathBuf};

/// Set (by `vcan-tests/run`) when the suite runs inside the software-emulated VM.
pub const IN_VM_VAR: &str = "VCAN_IN_VM";

/// The share of control cycles a test may find incomplete (an encoder frame or the command
/// later than the next SYNC) inside the VM, where the guest stalls for tens of milliseconds
/// now and then: 3 % (runs of the timing test there have seen 5 to 9 of about 1500 at 10 ms on
/// a fast host, 14 of 754 at 20 ms and 6 of 385 at 40 ms on a host a fifth of whose CPU time
/// the machine under it took). Zero elsewhere: on a machine that is not emulated every cycle
/// is complete.
pub fn incomplete_cycle_share() -> f64 {
    if std::env::var_os(IN_VM_VAR).is_some() {
        0.03
    } else {
        0.0
    }
}

/// Environment variable naming the directory of the rig's binaries.
pub const BIN_DIR_VAR: &str = "PENDULUM_BIN_DIR";

/// The directory of the rig's binaries.
pub fn bin_dir() -> PathBuf {
    match std::env::var_os(BIN_DIR_VAR) {
        Some(dir) if !dir.is_empty() => PathBuf::from(dir),
        _ => Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/release"),
    }
}

/// The path of one of the rig's binaries (`controller`, `drive-emulator`, `encoder-emulator`).
///
/// # Panics
/// It does not exist.
pub fn bin(name: &str) -> PathBuf {
    let path = bin_dir().join(name);
    if !path.is_file() {
        panic!(
            "binary `{name}` not found at {} ({BIN_DIR_VAR}={:?}): build the workspace with \
             `cargo build --release --bins` or run the suite through vcan-tests/run",
            path.display(),
            std::env::var_os(BIN_DIR_VAR)
        );
    }
    path
}

/// The path of a tool found on `PATH` (`candump`, `cansend`, `cangen`, `stdbuf`).
///
/// # Panics
/// It is not on `PATH`.
pub fn tool(name: &str) -> PathBuf {
    let path = std::env::var_os("PATH").unwrap_or_default();
    std::env::split_paths(&path)
        .map(|dir| dir.join(name))
        .find(|candidate| candidate.is_file())
        .unwrap_or_else(|| {
            panic!("`{name}` is not on PATH: install can-utils (vcan-tests/run does) and coreutils")
        })
}

/// Environment variable giving the real-time (SCHED_RR) priority of the rig's programs.
pub const RT_PRIORITY_VAR: &str = "VCAN_RT_PRIORITY";

/// The SCHED_RR priority to run the rig's programs at (`chrt -r`), if any: a deployed
/// controller runs with one, and inside a software-emulated VM it keeps the loop's wake-ups
/// from queueing behind candump and the other programs. Unset, empty or 0: normal scheduling.
///
/// # Panics
/// The variable is not a priority 0..=99.
pub fn rt_priority() -> Option<u8> {
    let value = std::env::var(RT_PRIORITY_VAR).ok()?;
    let priority: u8 = value
        .trim()
        .parse()
        .ok()
        .filter(|p| *p <= 99)
        .unwrap_or_else(|| panic!("{RT_PRIORITY_VAR}={value:?}: expected a priority 0..=99"));
    (priority > 0).then_some(priority)
}

/// A command that runs one of the rig's binaries, at [`rt_priority`] when one is set.
pub fn program(name: &str) -> std::process::Command {
    let path = bin(name);
    match rt_priority() {
        Some(priority) => {
            let mut command = std::process::Command::new(tool("chrt"));
            command.arg("-r").arg(priority.to_string()).arg(path);
            command
        }
        None => std::process::Command::new(path),
    }
}

/// Environment variable naming the Python that has python-canopen (set by `vcan-tests/run`).
pub const PYTHON_VAR: &str = "VCAN_PYTHON";

/// A command that runs one of the suite's python-canopen scripts (`vcan-tests/py/NAME`).
///
/// # Panics
/// `VCAN_PYTHON` is unset (the suite was not started through `vcan-tests/run`).
pub fn python_script(name: &str) -> std::process::Command {
    let python = std::env::var_os(PYTHON_VAR).unwrap_or_else(|| {
        panic!(
            "{PYTHON_VAR} is unset: run the suite through vcan-tests/run, which installs python-canopen"
        )
    });
    let mut command = std::process::Command::new(python);
    // Nothing to write next to the scripts: the VM shares this tree read-only.
    command.env("PYTHONDONTWRITEBYTECODE", "1");
    command.arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("py").join(name));
    command
}

/// One of the project's device descriptions (`protocol/eds/NAME`).
pub fn eds(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../protocol/eds")
        .join(name)
}
