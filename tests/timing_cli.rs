//! `controller timing` as a program: inputs (file, stdin, gzip), outputs (text, JSON, plots),
//! thresholds and exit codes, on the fixture logs of the timing crate.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("crates/timing/tests/fixtures")
        .join(name)
}

/// A fresh directory for one test.
fn scratch(test: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("timing-cli-{}-{test}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn timing(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_controller"))
        .arg("timing")
        .args(args)
        .output()
        .expect("run controller")
}

fn path(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn json(output: &Output) -> serde_json::Value {
    serde_json::from_slice(&output.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&output.stdout)))
}

fn stdout(output: &Output) -> String {
    String::from_utf8_lossy(&output.stdout).into_owned()
}

fn stderr(output: &Output) -> String {
    String::from_utf8_lossy(&output.stderr).into_owned()
}

fn command_stream(report: &serde_json::Value) -> &serde_json::Value {
    report["cycle"]["streams"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["id"] == 0x201)
        .unwrap()
}

#[test]
fn text_report() {
    let out = timing(&[path(&fixture("late_command.log"))]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let text = stdout(&out);
    assert!(
        text.contains("Control cycle on vcan0 (SYNC 080, Ts = 10000 µs)"),
        "{text}"
    );
    assert!(text.contains("201 command"));
    assert!(text.contains("Bus load at 1000000 bit/s"));
    assert!(text.contains("Worst-case response times"));
}

#[test]
fn json_report() {
    let out = timing(&[path(&fixture("late_command.log")), "--json"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let report = json(&out);
    assert_eq!(report["cycle"]["syncs"], 5);
    assert_eq!(command_stream(&report)["latency_us"]["max"], 2500.0);
    assert_eq!(report["bitrate"], 1_000_000);
    assert_eq!(report["checks"].as_array().unwrap().len(), 0);
}

/// `--max-latency 2ms` fails on the 2.5 ms command (exit 1, one line naming it), after the
/// report; 3 ms passes.
#[test]
fn max_latency_sets_the_exit_status() {
    let log = fixture("late_command.log");
    let out = timing(&[path(&log), "--max-latency", "2ms"]);
    assert_eq!(out.status.code(), Some(1));
    let err = stderr(&out);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains("201 command: latency 2500.0 µs > 2000.0 µs"),
        "{err}"
    );
    assert!(stdout(&out).contains("Check max-latency (limit 2000): FAILED"));

    let out = timing(&[path(&log), "--max-latency", "3ms", "--json"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let report = json(&out);
    assert_eq!(report["checks"][0]["name"], "max-latency");
    assert_eq!(report["checks"][0]["passed"], true);
    assert_eq!(report["checks"][0]["worst"], 2500.0);
}

/// A missing encoder frame is a deadline miss: it fails `--max-latency` whatever the limit.
#[test]
fn missing_frame_fails_max_latency() {
    let out = timing(&[
        path(&fixture("missing_encoder.log")),
        "--max-latency",
        "5ms",
    ]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out).contains("183 encoder: missing in 1 of 4 cycles"),
        "{}",
        stderr(&out)
    );
}

/// One SYNC 300 µs late: jitter 300 µs.
#[test]
fn max_jitter() {
    let dir = scratch("jitter");
    let log = dir.join("jitter.log");
    let mut text = String::new();
    for k in 0..10u64 {
        let late = if k == 4 { 300 } else { 0 };
        let t = 1_700_000_000_000_000 + k * 10_000 + late;
        text += &format!(
            "({}.{:06}) vcan0 080#{:02X}\n",
            t / 1_000_000,
            t % 1_000_000,
            k + 1
        );
    }
    std::fs::write(&log, text).unwrap();
    let out = timing(&[path(&log), "--max-jitter", "200us"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out).contains("SYNC jitter 300.0 µs > 200.0 µs"),
        "{}",
        stderr(&out)
    );
    let out = timing(&[path(&log), "--max-jitter", "0.4ms"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
}

/// bits.log carries 162 exact bits over one second: a load of 0.0162 %.
#[test]
fn max_load() {
    let log = fixture("bits.log");
    let out = timing(&[path(&log), "--max-load", "0.0001"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("vcan0: bus load (exact stuffing, whole log) 0.016% > 0.010%"));
    let out = timing(&[path(&log), "--max-load", "0.6"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    // Worst-case stuffing counts 175 bits: still under 0.0002, over 0.00017.
    let out = timing(&[
        path(&log),
        "--max-load",
        "0.00017",
        "--load-stuffing",
        "worst-case",
    ]);
    assert_eq!(out.status.code(), Some(1));
    let out = timing(&[
        path(&log),
        "--max-load",
        "0.00017",
        "--load-stuffing",
        "exact",
    ]);
    assert_eq!(out.status.code(), Some(0));
}

#[test]
fn stdin_and_gzip_read_the_same_log() {
    let log = fixture("late_command.log");
    let reference = json(&timing(&[path(&log), "--json"]));

    let mut child = Command::new(env!("CARGO_BIN_EXE_controller"))
        .args(["timing", "-", "--json"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(&std::fs::read(&log).unwrap())
        .unwrap();
    let piped = child.wait_with_output().unwrap();
    assert_eq!(piped.status.code(), Some(0));
    assert_eq!(json(&piped)["cycle"], reference["cycle"]);

    let dir = scratch("gzip");
    let gz = dir.join("late_command.log.gz");
    let mut encoder = flate2::write::GzEncoder::new(
        std::fs::File::create(&gz).unwrap(),
        flate2::Compression::default(),
    );
    encoder.write_all(&std::fs::read(&log).unwrap()).unwrap();
    encoder.finish().unwrap();
    let zipped = timing(&[path(&gz), "--json"]);
    assert_eq!(zipped.status.code(), Some(0), "{}", stderr(&zipped));
    assert_eq!(json(&zipped)["cycle"], reference["cycle"]);
    assert_eq!(json(&zipped)["interfaces"], reference["interfaces"]);
}

#[test]
fn malformed_lines_are_reported_and_skipped() {
    let out = timing(&[path(&fixture("log_forms.log"))]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let text = stdout(&out);
    assert!(text.contains("line 15: bad identifier"), "{text}");
    assert!(text.contains("CAPTURE LOSS: 3 frames dropped"), "{text}");
    let out = timing(&[path(&fixture("log_forms.log")), "--json"]);
    assert!(stderr(&out).contains("1 malformed lines skipped (first: line 15: bad identifier)"));
}

#[test]
fn plots() {
    let dir = scratch("plots");
    for name in ["timing.png", "timing.svg"] {
        let file = dir.join(name);
        let out = timing(&[path(&fixture("late_command.log")), "--plot", path(&file)]);
        assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
        let bytes = std::fs::read(&file).unwrap();
        assert!(bytes.len() > 1000, "{name}: {} bytes", bytes.len());
        if name.ends_with("png") {
            assert_eq!(&bytes[..4], b"\x89PNG");
        } else {
            let svg = String::from_utf8(bytes).unwrap();
            assert!(svg.contains("SYNC lateness against the ideal grid"));
        }
    }
}

#[test]
fn configuration_and_overrides() {
    let dir = scratch("config");
    let config = dir.join("rig.toml");
    std::fs::write(
        &config,
        "[bus]\nbitrate = 500000\n\n[timing]\nsample_period_s = 0.02\n",
    )
    .unwrap();
    let log = fixture("cycles.log");
    let report = json(&timing(&[path(&log), "--config", path(&config), "--json"]));
    assert_eq!(report["bitrate"], 500_000);
    assert_eq!(report["cycle"]["nominal_period_us"], 20_000.0);
    // Options win over the file.
    let report = json(&timing(&[
        path(&log),
        "--config",
        path(&config),
        "--bitrate",
        "250000",
        "--ts",
        "10ms",
        "--command-id",
        "0x301",
        "--json",
    ]));
    assert_eq!(report["bitrate"], 250_000);
    assert_eq!(report["cycle"]["nominal_period_us"], 10_000.0);
    let streams = report["cycle"]["streams"].as_array().unwrap();
    let command = streams.iter().find(|s| s["role"] == "command").unwrap();
    assert_eq!(command["id"], 0x301);
    assert_eq!(command["received"], 0);
    assert_eq!(command["missing"], 3);
}

#[test]
fn interface_filter() {
    let report = json(&timing(&[
        path(&fixture("log_forms.log")),
        "--iface",
        "vcan1",
        "--json",
    ]));
    let names: Vec<&str> = report["interfaces"]
        .as_array()
        .unwrap()
        .iter()
        .map(|i| i["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["vcan1"]);
    assert_eq!(report["input"]["filtered"], 11);
    assert!(report["cycle"].is_null());
}

#[test]
fn usage_errors_exit_2_naming_the_value() {
    let log = fixture("cycles.log");
    let cases: [(&[&str], &str); 6] = [
        (&["--ts", "0"], "--ts 0"),
        (&["--bitrate", "0"], "--bitrate 0"),
        (&["--ts", "10parsecs"], "10parsecs"),
        (&["--sync-id", "800"], "800"),
        (&["--plot", "out.jpg"], "out.jpg"),
        (&["--max-load", "-1"], "-1"),
    ];
    for (args, named) in cases {
        let mut all = vec![path(&log)];
        all.extend_from_slice(args);
        let out = timing(&all);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {}", stderr(&out));
        assert!(stderr(&out).contains(named), "{args:?}: {}", stderr(&out));
    }
    let out = timing(&["/nonexistent/candump.log"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("/nonexistent/candump.log"));
}

#[test]
fn a_log_without_frames_fails() {
    let dir = scratch("empty");
    let log = dir.join("empty.log");
    std::fs::write(&log, "this is not a candump log\n").unwrap();
    let out = timing(&[path(&log)]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out).contains("no frames in the log (1 lines, 1 malformed)"),
        "{}",
        stderr(&out)
    );
}
