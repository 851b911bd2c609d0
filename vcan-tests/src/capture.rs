//! candump recording a bus for the whole test.
//!
//! candump runs as `candump -L -d <iface>` (the log format of `candump -l`, on stdout) under
//! `stdbuf -oL`, writing into a file in the test's directory. Line buffering lets a test poll
//! the log while the bus runs ("wait until the boot-up frame 0x701 is logged"); `candump -l`
//! itself buffers its file until it exits. The recorder counts as started only once the kernel
//! lists candump's receiver on the interface, so nothing sent afterwards can be missed.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use crate::candump::Log;
use crate::env::{rt_priority, tool};

/// candump's socket receive buffer, in bytes (`-r`; root may exceed `rmem_max`).
const RECEIVE_BUFFER: &str = "8388608";
use crate::iface;
use crate::process::{POLL, Proc};

/// A candump process recording one interface into `<dir>/candump-<iface>.log`.
#[derive(Debug)]
pub struct Candump {
    iface: String,
    log: PathBuf,
    proc: Proc,
}

impl Candump {
    /// Start recording `iface`; returns once candump's socket is bound.
    ///
    /// # Panics
    /// The interface is missing, or candump is not listening within 10 s.
    pub fn start(dir: &Path, iface_name: &str) -> Candump {
        iface::require(iface_name);
        let before = iface::receivers(iface_name);
        let name = format!("candump-{iface_name}");
        // Above the rig's programs when they run real-time, with a large receive buffer, and
        // reporting drops (-d): a log that lost frames must not pass for a complete one.
        let mut command = match rt_priority() {
            Some(priority) => {
                let mut chrt = Command::new(tool("chrt"));
                chrt.arg("-f")
                    .arg((priority + 10).min(99).to_string())
                    .arg(tool("stdbuf"));
                chrt
            }
            None => Command::new(tool("stdbuf")),
        };
        command
            .arg("-oL")
            .arg(tool("candump"))
            .args(["-L", "-d", "-r", RECEIVE_BUFFER])
            .arg(iface_name);
        let mut proc = Proc::spawn_to(&name, command, dir, &format!("{name}.log"));
        let log = proc.stdout_path().to_owned();
        let deadline = Instant::now() + Duration::from_secs(10);
        while iface::receivers(iface_name) <= before {
            proc.assert_running("candump starting");
            if Instant::now() >= deadline {
                panic!(
                    "candump on {iface_name} is not listening after 10 s ({before} receivers \
                     before it, {} now):\n{}",
                    iface::receivers(iface_name),
                    std::fs::read_to_string("/proc/net/can/rcvlist_all").unwrap_or_default()
                );
            }
            std::thread::sleep(POLL);
        }
        Candump {
            iface: iface_name.to_owned(),
            log,
            proc,
        }
    }

    /// The interface it records.
    pub fn iface(&self) -> &str {
        &self.iface
    }

    /// The log file (complete once [`Candump::stop`] returned).
    pub fn path(&self) -> &Path {
        &self.log
    }

    /// The log so far (a half-written last line is left out).
    ///
    /// # Panics
    /// candump has died.
    pub fn snapshot(&mut self) -> Log {
        self.proc.assert_running("reading the candump log");
        Log::read(&self.log, false).unwrap_or_else(|e| panic!("{}: {e}", self.log.display()))
    }

    /// Poll the log until `done` holds, at most `timeout`; returns the log that satisfied it.
    ///
    /// # Panics
    /// The deadline passed (the message says what was awaited) or candump died.
    pub fn wait_for(
        &mut self,
        timeout: Duration,
        what: &str,
        mut done: impl FnMut(&Log) -> bool,
    ) -> Log {
        let deadline = Instant::now() + timeout;
        loop {
            let log = self.snapshot();
            if done(&log) {
                return log;
            }
            if Instant::now() >= deadline {
                panic!(
                    "{what}: not seen in the candump log of {} within {timeout:?} ({} frames \
                     logged, {})",
                    self.iface,
                    log.records.len(),
                    self.log.display()
                );
            }
            std::thread::sleep(POLL);
        }
    }

    /// Stop candump and return the complete log.
    ///
    /// # Panics
    /// candump had died before, or the log holds a line candump would not have written.
    pub fn stop(mut self) -> Log {
        self.proc.assert_running("stopping candump");
        self.proc.stop(Duration::from_secs(5));
        let log =
            Log::read(&self.log, true).unwrap_or_else(|e| panic!("{}: {e}", self.log.display()));
        if log.dropped > 0 {
            panic!(
                "candump on {} dropped {} frames: {} is incomplete",
                self.iface,
                log.dropped,
                self.log.display()
            );
        }
        if let Some((line, text, reason)) = log.malformed.first() {
            panic!(
                "{}:{line}: {reason}: {text:?} ({} malformed lines)",
                self.log.display(),
                log.malformed.len()
            );
        }
        eprintln!(
            "[candump-{}] {} frames logged to {}",
            self.iface,
            log.records.len(),
            self.log.display()
        );
        log
    }
}
