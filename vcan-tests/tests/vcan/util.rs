//! The test macro and the helpers the tests share.

/// Define a test that holds the buses and gets a fresh directory (`$dir: &TestDir`).
macro_rules! vcan_test {
    ($(#[$meta:meta])* $name:ident, |$dir:ident| $body:block) => {
        $(#[$meta])*
        #[test]
        fn $name() {
            let _bus = vcan_tests::bus_lock();
            let dir = vcan_tests::TestDir::new(module_path!(), stringify!($name));
            let $dir = &dir;
            $body
        }
    };
}

use std::process::ExitStatus;
use std::time::Duration;

use vcan_tests::candump::{Log, Record};
use vcan_tests::rig::Recording;

/// Panic unless program `name` of `recording` exited with `code`.
pub fn assert_exit(recording: &Recording, name: &str, code: i32) {
    let status: Option<ExitStatus> = recording.exit(name);
    let output = recording
        .outputs
        .iter()
        .filter(|(n, _)| n.starts_with(name))
        .map(|(n, text)| format!("----- {n} -----\n{}", tail(text, 30)))
        .collect::<String>();
    assert_eq!(
        status.and_then(|s| s.code()),
        Some(code),
        "{name} should exit with {code}, got {status:?}\n{output}"
    );
}

/// The last `lines` lines of `text`.
pub fn tail(text: &str, lines: usize) -> String {
    let all: Vec<&str> = text.lines().collect();
    all[all.len().saturating_sub(lines)..].join("\n")
}

/// The frames of `log` around `time` (± `span`), for failure messages.
pub fn around(log: &Log, time: Duration, span: Duration) -> String {
    log.records
        .iter()
        .filter(|r| r.time + span >= time && r.time <= time + span)
        .take(60)
        .map(|r: &Record| format!("  {r}\n"))
        .collect()
}

/// Seconds between two log times, signed, for messages.
pub fn secs(from: Duration, to: Duration) -> f64 {
    to.as_secs_f64() - from.as_secs_f64()
}
