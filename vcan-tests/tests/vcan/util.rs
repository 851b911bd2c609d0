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
use vcan_tests::canopen::{TruthSample, truth};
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

/// The plant link's ground truth in `[from, to)`: at least half the states the drive publishes
/// in that span at its configured rate (`drive.physics_rate_hz / drive.plant_state_every`).
///
/// # Panics
/// Fewer states than that.
pub fn truth_between(recording: &Recording, from: Duration, to: Duration) -> Vec<TruthSample> {
    let states: Vec<_> = truth(&recording.plant)
        .into_iter()
        .filter(|t| t.time >= from && t.time < to)
        .collect();
    let expected = states_published(recording, to.saturating_sub(from));
    assert!(
        states.len() as f64 >= 0.5 * expected,
        "only {} plant states in {:.1} s, where the drive publishes {expected:.0}",
        states.len(),
        secs(from, to)
    );
    states
}

/// How many true states the drive publishes on the plant link in `span` at its configured rate
/// (`drive.physics_rate_hz / drive.plant_state_every`).
pub fn states_published(recording: &Recording, span: Duration) -> f64 {
    let drive = &recording.config.drive;
    span.as_secs_f64() * drive.physics_rate_hz / f64::from(drive.plant_state_every.max(1))
}

/// Print the largest |angle| of `states` (times from `t0`) under `tag` and panic beyond
/// `limit_deg`; returns it.
pub fn assert_peak_angle(tag: &str, states: &[TruthSample], t0: Duration, limit_deg: f64) -> f64 {
    let worst = states
        .iter()
        .max_by(|a, b| a.angle_deg().abs().total_cmp(&b.angle_deg().abs()))
        .expect("plant states");
    let peak = worst.angle_deg().abs();
    let at = secs(t0, worst.time);
    eprintln!("[{tag}] peak |angle| {peak:.3}° at t = {at:.2} s");
    assert!(
        peak <= limit_deg,
        "[{tag}] pendulum at {:.2}° at t = {at:.2} s (limit ±{limit_deg}°)",
        worst.angle_deg()
    );
    peak
}

/// Print the mean cart position over the second before `end` against `target` under `tag`,
/// and panic beyond `tolerance_m`; returns it.
pub fn assert_final_cart(
    tag: &str,
    states: &[TruthSample],
    end: Duration,
    target: f64,
    tolerance_m: f64,
) -> f64 {
    let last_second: Vec<f64> = states
        .iter()
        .filter(|t| t.time + Duration::from_secs(1) >= end && t.time < end)
        .map(|t| t.cart_m())
        .collect();
    assert!(
        !last_second.is_empty(),
        "[{tag}] no plant state in the last second"
    );
    let final_m = last_second.iter().sum::<f64>() / last_second.len() as f64;
    eprintln!(
        "[{tag}] final cart {:.2} mm, target {:.2} mm, error {:+.2} mm",
        final_m * 1e3,
        target * 1e3,
        (final_m - target) * 1e3
    );
    assert!(
        (final_m - target).abs() <= tolerance_m,
        "[{tag}] cart ended at {:.2} mm, {:.2} mm from the target {:.2} mm",
        final_m * 1e3,
        (final_m - target).abs() * 1e3,
        target * 1e3
    );
    final_m
}

/// The median, 99th percentile and largest of `values` (sorted in place).
///
/// # Panics
/// `values` is empty.
pub fn quantiles(values: &mut [f64]) -> (f64, f64, f64) {
    assert!(!values.is_empty(), "no values");
    values.sort_by(f64::total_cmp);
    let at = |q: f64| values[((values.len() - 1) as f64 * q).round() as usize];
    (at(0.5), at(0.99), at(1.0))
}
