//! Child processes of a test: the rig's programs and the can-utils tools.
//!
//! Every process writes its stdout and stderr to files in the test's directory (they stay there
//! for a post-mortem and are printed when a test fails), is waited for with a deadline, and is
//! killed when its handle is dropped, so a failing test never leaves a process on the bus.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// How often a condition with a deadline is looked at.
pub const POLL: Duration = Duration::from_millis(10);

/// A running (or finished) child process.
#[derive(Debug)]
pub struct Proc {
    name: String,
    child: Child,
    status: Option<ExitStatus>,
    stdout: PathBuf,
    stderr: PathBuf,
}

impl Proc {
    /// Start `command` as `name`, with stdout/stderr in `<dir>/<name>.out` and `<name>.err`.
    ///
    /// # Panics
    /// The program cannot be started (the message names it).
    pub fn spawn(name: &str, command: Command, dir: &Path) -> Proc {
        Proc::spawn_to(name, command, dir, &format!("{name}.out"))
    }

    /// Start `command` as `name`, with stdout in `<dir>/<stdout_file>` and stderr in
    /// `<dir>/<name>.err`.
    ///
    /// # Panics
    /// The program cannot be started (the message names it).
    pub fn spawn_to(name: &str, mut command: Command, dir: &Path, stdout_file: &str) -> Proc {
        let stdout = dir.join(stdout_file);
        let stderr = dir.join(format!("{name}.err"));
        let out = File::create(&stdout).unwrap_or_else(|e| panic!("{}: {e}", stdout.display()));
        let err = File::create(&stderr).unwrap_or_else(|e| panic!("{}: {e}", stderr.display()));
        command
            .stdin(Stdio::null())
            .stdout(out)
            .stderr(err)
            .current_dir(dir);
        let child = command
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {name} ({command:?}): {e}"));
        eprintln!("[{name}] started, pid {}: {command:?}", child.id());
        Proc {
            name: name.to_owned(),
            child,
            status: None,
            stdout,
            stderr,
        }
    }

    /// The process's name in messages.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Its process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Where its stdout goes.
    pub fn stdout_path(&self) -> &Path {
        &self.stdout
    }

    /// Its exit status, if it has exited.
    pub fn try_status(&mut self) -> Option<ExitStatus> {
        if self.status.is_none() {
            self.status = self.child.try_wait().ok().flatten();
        }
        self.status
    }

    /// True while it runs.
    pub fn is_running(&mut self) -> bool {
        self.try_status().is_none()
    }

    /// Send a signal (`libc::SIGINT`, `libc::SIGTERM`, ...); a no-op once it has exited.
    pub fn signal(&mut self, signal: libc::c_int) {
        if self.is_running() {
            let pid = libc::pid_t::try_from(self.pid()).expect("pid fits pid_t");
            // SAFETY: kill(2) has no memory effects; the pid is our own unreaped child, so it
            // cannot have been recycled for another process.
            unsafe {
                libc::kill(pid, signal);
            }
        }
    }

    /// `kill -9` it and reap it; returns the instant the signal was sent.
    pub fn kill9(&mut self) -> Instant {
        let sent = Instant::now();
        self.signal(libc::SIGKILL);
        self.wait_timeout(Duration::from_secs(5))
            .unwrap_or_else(|| panic!("{} survived SIGKILL for 5 s", self.name));
        eprintln!("[{}] killed with SIGKILL", self.name);
        sent
    }

    /// Wait for it to exit, at most `timeout`.
    pub fn wait_timeout(&mut self, timeout: Duration) -> Option<ExitStatus> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(status) = self.try_status() {
                return Some(status);
            }
            if Instant::now() >= deadline {
                return None;
            }
            std::thread::sleep(POLL);
        }
    }

    /// Ask it to stop (SIGINT), then SIGKILL after `grace`; returns how it ended.
    pub fn stop(&mut self, grace: Duration) -> ExitStatus {
        self.signal(libc::SIGINT);
        if let Some(status) = self.wait_timeout(grace) {
            return status;
        }
        eprintln!("[{}] ignored SIGINT for {grace:?}; killing it", self.name);
        self.signal(libc::SIGKILL);
        self.wait_timeout(Duration::from_secs(5))
            .unwrap_or_else(|| panic!("{} survived SIGKILL for 5 s", self.name))
    }

    /// Panic (with its output) unless it is still running.
    pub fn assert_running(&mut self, context: &str) {
        if let Some(status) = self.try_status() {
            panic!(
                "{context}: {} exited ({status}) but should be running\n{}",
                self.name,
                self.report(40)
            );
        }
    }

    /// Everything it wrote to stderr so far.
    pub fn stderr_text(&self) -> String {
        read_lossy(&self.stderr)
    }

    /// Everything it wrote to stdout so far.
    pub fn stdout_text(&self) -> String {
        read_lossy(&self.stdout)
    }

    /// The last `lines` lines of its stdout and stderr, labelled.
    pub fn report(&self, lines: usize) -> String {
        let mut text = String::new();
        for (label, body) in [
            ("stdout", self.stdout_text()),
            ("stderr", self.stderr_text()),
        ] {
            let all: Vec<&str> = body.lines().collect();
            if all.is_empty() {
                continue;
            }
            let shown = &all[all.len().saturating_sub(lines)..];
            text += &format!(
                "----- {} {label} ({} lines, last {}) -----\n",
                self.name,
                all.len(),
                shown.len()
            );
            for line in shown {
                text += line;
                text.push('\n');
            }
        }
        text
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if self.is_running() {
            self.signal(libc::SIGKILL);
            let _ = self.child.wait();
        }
        if std::thread::panicking() {
            eprint!("{}", self.report(30));
        }
    }
}

fn read_lossy(path: &Path) -> String {
    std::fs::read(path)
        .map(|bytes| String::from_utf8_lossy(&bytes).into_owned())
        .unwrap_or_default()
}

/// Run a short command to completion (at most `timeout`) and return its stdout.
///
/// # Panics
/// It cannot start, does not finish in time, or exits non-zero (the message has its output).
pub fn run_ok(mut command: Command, timeout: Duration) -> String {
    let description = format!("{command:?}");
    let mut child = command
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot start {description}: {e}"));
    let deadline = Instant::now() + timeout;
    while child.try_wait().ok().flatten().is_none() {
        if Instant::now() >= deadline {
            let _ = child.kill();
            let (stdout, stderr) = match child.wait_with_output() {
                Ok(output) => (
                    String::from_utf8_lossy(&output.stdout).into_owned(),
                    String::from_utf8_lossy(&output.stderr).into_owned(),
                ),
                Err(e) => (String::new(), format!("(its output is lost: {e})")),
            };
            panic!("{description} did not finish within {timeout:?}; it wrote:\n{stdout}{stderr}");
        }
        std::thread::sleep(POLL);
    }
    let output = child.wait_with_output().expect("collect output");
    let stdout = String::from_utf8_lossy(&output.stdout).into_owned();
    if !output.status.success() {
        panic!(
            "{description} failed ({}):\n{stdout}{}",
            output.status,
            String::from_utf8_lossy(&output.stderr)
        );
    }
    stdout
}
