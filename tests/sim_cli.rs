//! `controller sim` as a program: what it writes, what it prints, its exit codes, and that
//! `controller timing` reads its candump log.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn scratch(test: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("sim-cli-{}-{test}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn controller(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_controller"))
        .args(args)
        .output()
        .expect("run controller")
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn sim_writes_telemetry_candump_plots_and_a_summary() {
    let dir = scratch("outputs");
    let out = controller(&[
        "sim",
        "--duration",
        "4",
        "--step",
        "0.05@1",
        "--out",
        s(&dir),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("settling time (2 %)"), "{text}");
    for file in [
        "telemetry.csv",
        "control.log",
        "response.png",
        "response.svg",
        "summary.json",
    ] {
        let meta = std::fs::metadata(dir.join(file)).unwrap_or_else(|e| panic!("{file}: {e}"));
        assert!(meta.len() > 100, "{file} is nearly empty");
    }
    let csv = std::fs::read_to_string(dir.join("telemetry.csv")).unwrap();
    assert!(
        csv.lines()
            .next()
            .unwrap()
            .starts_with("time_s,sync_counter,")
    );
    assert!(csv.lines().count() > 400);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["stop"], "requested");
    assert!((summary["summary"]["step_size"].as_f64().unwrap() - 0.05).abs() < 1e-12);

    // The candump log is what `controller timing` analyses: every cycle complete, no lost SYNC.
    let timing = controller(&[
        "timing",
        s(&dir.join("control.log")),
        "--json",
        "--max-latency",
        "2ms",
    ]);
    assert!(
        timing.status.success(),
        "{}",
        String::from_utf8_lossy(&timing.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&timing.stdout).unwrap();
    let cycle = &report["cycle"];
    assert_eq!(cycle["lost_syncs"], 0);
    let syncs = cycle["syncs"].as_u64().unwrap();
    assert!(syncs >= 400, "{syncs} SYNCs");
    for stream in cycle["streams"].as_array().unwrap() {
        assert_eq!(stream["missing"], 0, "{stream}");
    }
}

#[test]
fn a_bad_config_exits_2_naming_the_value() {
    let dir = scratch("bad-config");
    let file = dir.join("bad.toml");
    std::fs::write(&file, "[timing]\nsample_period_s = -1\n").unwrap();
    let out = controller(&["sim", "--config", s(&file), "--out", s(&dir)]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("timing.sample_period_s = -1"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "one line: {err}");

    let out = controller(&["sim", "--step", "abc", "--out", s(&dir)]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--step \"abc\""));

    // The truth is checked like the model, its keys named.
    let out = controller(&["sim", "--truth", "cart.servo_gain=-1", "--out", s(&dir)]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("truth.cart.servo_gain = -1: must be"), "{err}");
    let out = controller(&["sim", "--truth", "cart.gain=1", "--out", s(&dir)]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--truth cart.gain=1: truth.cart.gain = 1: "),
        "{err}"
    );
    let out = controller(&["sim", "--gain-factor", "0", "--out", s(&dir)]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("truth.cart.servo_gain = 0: must be"), "{err}");
}

#[test]
fn a_fault_stop_exits_1() {
    let dir = scratch("fault");
    let out = controller(&[
        "sim",
        "--duration",
        "8",
        "--step",
        "0.47@1",
        "--out",
        s(&dir),
        "--no-plots",
    ]);
    assert_eq!(
        out.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("soft limit"));
}

#[test]
fn print_config_round_trips() {
    let dir = scratch("print-config");
    let out = controller(&["print-config"]);
    assert!(out.status.success());
    let file = dir.join("printed.toml");
    std::fs::write(&file, &out.stdout).unwrap();
    let parsed = rig::Config::from_toml_str(&std::fs::read_to_string(&file).unwrap()).unwrap();
    assert_eq!(parsed, rig::Config::default());
}

#[test]
fn a_truth_setting_without_a_value_is_a_usage_error_in_sim_and_identify() {
    for args in [
        &["sim", "--truth", "cart.servo_gain"][..],
        &["identify", "--sim", "--truth", "cart.servo_gain"][..],
    ] {
        let out = controller(args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(
            stderr.contains("--truth \"cart.servo_gain\": expected KEY=VALUE"),
            "{args:?}: {stderr}"
        );
    }
}
