//! `controller decode` as a program: forms, `--changes`, `--node`, gzip input, bad input.

use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, Output};

fn fixture() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("crates/decode/tests/fixtures/enable_fault.log")
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("decode-cli-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn decode(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_controller"))
        .arg("decode")
        .args(args)
        .output()
        .expect("run controller decode")
}

fn stdout(out: &Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn changes_of_the_fixture() {
    let out = decode(&[fixture().to_str().unwrap(), "--changes", "--node", "1"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 14, "{text}");
    assert_eq!(lines[0], "(1700000000.000000) node 1: NMT boot-up");
    assert_eq!(
        lines[7],
        "(1700000000.140150) node 1: CiA 402 switched on → fault"
    );
    assert_eq!(
        lines[13],
        "(1700000000.190150) node 1: CiA 402 switched on → operation enabled"
    );
    assert!(
        stderr(&out).contains(
            "37 lines, 34 frames decoded; skipped: 2 of other nodes, 1 comments/annotations"
        ),
        "{}",
        stderr(&out)
    );
}

#[test]
fn json_and_gzip() {
    let dir = scratch("gz");
    let gz = dir.join("log.gz");
    let mut encoder = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
    encoder
        .write_all(&std::fs::read(fixture()).unwrap())
        .unwrap();
    let compressed = encoder.finish().unwrap();
    std::fs::write(&gz, &compressed).unwrap();
    let out = decode(&[gz.to_str().unwrap(), "--json"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    assert_eq!(text.lines().count(), 36);
    for line in text.lines() {
        let value: serde_json::Value = serde_json::from_str(line).unwrap();
        assert!(value["kind"].is_string());
    }
    // A truncated gzip: what was read is decoded, then a one-line reason and exit 1.
    std::fs::write(&gz, &compressed[..compressed.len() / 2]).unwrap();
    let out = decode(&[gz.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("input ends after line"),
        "{}",
        stderr(&out)
    );
}

#[test]
fn bad_input_and_usage() {
    let dir = scratch("bad");
    let log = dir.join("garbage.log");
    let mut bytes: Vec<u8> = (0..20_000u32).map(|i| (i * 7919 % 251) as u8).collect();
    bytes.extend(std::iter::repeat_n(b'x', 3_000_000));
    bytes.extend_from_slice(b"\n  can0  701   [1]  05\n");
    std::fs::write(&log, &bytes).unwrap();
    let out = decode(&[log.to_str().unwrap()]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(stdout(&out).contains("node 1 heartbeat: operational"));
    assert!(stderr(&out).contains("malformed"), "{}", stderr(&out));
    let out = decode(&[fixture().to_str().unwrap(), "--node", "300"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("300"));
    let out = decode(&[fixture().to_str().unwrap(), "--eds", "1=/nonexistent.eds"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("/nonexistent.eds"),
        "{}",
        stderr(&out)
    );
}

#[test]
fn timing_says_a_log_without_timestamps_cannot_be_timed() {
    let dir = scratch("untimed");
    let log = dir.join("console.log");
    std::fs::write(
        &log,
        "  can0  080   [1]  01\n  can0  181   [6]  37 02 00 00 00 00\n",
    )
    .unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_controller"))
        .args(["timing", log.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out)
            .contains("the log has no timestamps: timing analysis needs candump -l, -L or -t"),
        "{}",
        stderr(&out)
    );
}
