//! The cycle on the live bus: the candump log of the control bus, recorded throughout, shows
//! no lost SYNC, both encoder frames and one command in every cycle; `controller timing`
//! reports the same and the controller's telemetry counts the same cycles.

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use vcan_tests::canopen::SYNC;
use vcan_tests::cycles;
use vcan_tests::env::{bin, incomplete_cycle_share};
use vcan_tests::process::run_ok;
use vcan_tests::rig::{self, ALL, Rig, RigSpec};

use crate::util::{around, assert_exit};

const RUN: Duration = Duration::from_secs(15);

/// The numbers under every key of `json` whose name contains `word`, with their paths.
fn numbers_named(json: &serde_json::Value, word: &str, path: &str, out: &mut Vec<(String, f64)>) {
    match json {
        serde_json::Value::Object(map) => {
            for (key, value) in map {
                let here = format!("{path}.{key}");
                if key.to_ascii_lowercase().contains(word) {
                    if let Some(n) = value.as_f64() {
                        out.push((here.clone(), n));
                    }
                }
                numbers_named(value, word, &here, out);
            }
        }
        serde_json::Value::Array(items) => {
            for (i, item) in items.iter().enumerate() {
                numbers_named(item, word, &format!("{path}[{i}]"), out);
            }
        }
        _ => {}
    }
}

/// The SYNC counters of the telemetry CSV the controller wrote.
fn telemetry_counters(csv: &Path) -> Vec<u8> {
    let text = std::fs::read_to_string(csv)
        .unwrap_or_else(|e| panic!("no telemetry from the controller at {}: {e}", csv.display()));
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("a CSV header").split(',').collect();
    let column = header
        .iter()
        .position(|h| h.trim() == "sync_counter")
        .unwrap_or_else(|| panic!("no sync_counter column in {}: {header:?}", csv.display()));
    lines
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            l.split(',')
                .nth(column)
                .and_then(|v| v.trim().parse().ok())
                .unwrap_or_else(|| panic!("bad telemetry row in {}: {l}", csv.display()))
        })
        .collect()
}

vcan_test!(
    every_cycle_is_complete_and_timing_and_telemetry_agree,
    |dir| {
        let telemetry_csv = dir.join("telemetry.csv");
        let spec = RigSpec {
            controller_args: vec!["--telemetry".into(), telemetry_csv.display().to_string()],
            ..RigSpec::default()
        };
        let mut rig = Rig::start(dir, spec);
        let nodes = rig.spec.nodes;
        rig.wait_balancing();
        rig.hold(RUN, &ALL);
        let stopped_at = rig::wall_now();
        let log_path = rig.control.path().to_owned();
        let recording = rig.stop();
        let ts = recording.timing().ts;
        let log = &recording.control;

        // Our own reading of the log: from the first cycle in which both encoders answer (the nodes
        // are operational) to the last SYNC before the controller was told to stop.
        let first = cycles::analyse(log, &nodes, 240, Duration::ZERO, stopped_at)
            .cycles
            .into_iter()
            .find(|c| c.has_both_encoders())
            .expect("a cycle with both encoder frames")
            .sync_time;
        let report = cycles::analyse(log, &nodes, 240, first, stopped_at.saturating_sub(ts));
        let n = report.cycles.len();
        eprintln!(
            "[timing] {n} cycles, {} lost SYNC, {} missing encoder, {} missing command, {} duplicate, \
         largest SYNC interval {:?}",
            report.lost_syncs,
            report.missing_encoder.len(),
            report.missing_command.len(),
            report.duplicate_command.len(),
            report.max_sync_interval
        );
        assert!(
            n as f64 >= 0.9 * RUN.as_secs_f64() / ts.as_secs_f64(),
            "only {n} cycles in {RUN:?}"
        );
        let show = |indices: &[usize]| -> String {
            indices
                .iter()
                .take(3)
                .map(|&i| around(log, report.cycles[i].sync_time, ts))
                .collect::<Vec<_>>()
                .join("  ...\n")
        };
        assert_eq!(report.lost_syncs, 0, "SYNC counter gaps");
        // Every cycle complete; in the emulated VM a stall may cost a few (reported).
        let allowed = (n as f64 * incomplete_cycle_share()).floor() as usize;
        eprintln!("[timing] incomplete cycles allowed here: {allowed} of {n}");
        assert!(
            report.missing_encoder.len() <= allowed,
            "{} cycles without both encoder frames (at most {allowed}), e.g.\n{}",
            report.missing_encoder.len(),
            show(&report.missing_encoder)
        );
        assert!(
            report.missing_command.len() + report.duplicate_command.len() <= allowed,
            "{} cycles without a command, {} with several (at most {allowed}), e.g.\n{}{}",
            report.missing_command.len(),
            report.duplicate_command.len(),
            show(&report.missing_command),
            show(&report.duplicate_command)
        );

        // `controller timing` on the same log.
        let mut command = Command::new(bin("controller"));
        command.arg("timing").arg(&log_path).arg("--json");
        let json = run_ok(command, Duration::from_secs(60));
        let json: serde_json::Value = serde_json::from_str(&json)
            .unwrap_or_else(|e| panic!("controller timing --json printed no JSON ({e}):\n{json}"));
        for word in ["lost", "missing"] {
            let mut found = Vec::new();
            numbers_named(&json, word, "", &mut found);
            assert!(
                !found.is_empty(),
                "controller timing --json reports nothing named *{word}*: {json:#}"
            );
            eprintln!("[timing] controller timing: {found:?}");
            // The whole log, boot and shutdown included: a stream may miss the one cycle the
            // stop cut short and the VM's stalls, nothing more; a lost SYNC is never allowed.
            let allowed = if word == "lost" {
                0.0
            } else {
                1.0 + allowed as f64
            };
            for (path, value) in found {
                assert!(
                    value <= allowed,
                    "controller timing reports {path} = {value} (at most {allowed})"
                );
            }
        }

        // The telemetry has one row per SYNC the controller sent, with the same counters.
        let telemetry = telemetry_counters(&telemetry_csv);
        let sent: Vec<u8> = log
            .with_id(SYNC)
            .filter_map(|r| r.data.first().copied())
            .collect();
        let offset = (0..=sent.len().saturating_sub(telemetry.len()))
            .find(|&o| sent[o..].starts_with(&telemetry))
            .unwrap_or_else(|| {
                panic!(
                    "telemetry's {} SYNC counters are not a run of the log's {} SYNCs",
                    telemetry.len(),
                    sent.len()
                )
            });
        eprintln!(
            "[timing] telemetry: {} rows, log: {} SYNCs (telemetry starts at SYNC #{offset})",
            telemetry.len(),
            sent.len()
        );
        assert!(
            sent.len() - telemetry.len() <= 2,
            "the log has {} SYNCs, the telemetry {} rows",
            sent.len(),
            telemetry.len()
        );

        for name in ALL {
            assert_exit(&recording, name, 0);
        }
    }
);
