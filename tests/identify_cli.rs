//! `controller identify --sim` as a program: what it writes and prints, and the one line and
//! exit code 1 of a rig it cannot identify.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn scratch(test: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("identify-cli-{}-{test}", std::process::id()));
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

/// Run `controller identify --sim` with `config` (TOML) and `extra` arguments.
fn identify(test: &str, config: &str, extra: &[&str]) -> (Output, PathBuf) {
    let dir = scratch(test);
    let file = dir.join("rig.toml");
    std::fs::write(&file, config).unwrap();
    let out_dir = dir.join("out");
    let mut args = vec![
        "identify",
        "--sim",
        "--config",
        s(&file),
        "--out",
        s(&out_dir),
    ];
    args.extend_from_slice(extra);
    (controller(&args), out_dir)
}

/// The one line a failed identification prints, and that nothing was written.
fn fails_with(out: &Output, out_dir: &Path, needle: &str) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    let lines: Vec<_> = stderr
        .lines()
        .filter(|l| l.starts_with("controller:"))
        .collect();
    assert_eq!(lines.len(), 1, "{stderr}");
    assert!(lines[0].contains(needle), "{stderr}");
    assert!(!out_dir.join("identified.toml").exists());
}

#[test]
fn identify_writes_the_configuration_the_report_and_the_fits_and_marks_what_differs() {
    let (out, dir) = identify(
        "outputs",
        "",
        &[
            "--truth",
            "cart.servo_gain=0.8",
            "--truth",
            "cart_encoder_direction=-1",
        ],
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for file in [
        "identified.toml",
        "report.json",
        "servo.png",
        "servo.svg",
        "swing.png",
        "swing.svg",
    ] {
        let meta = std::fs::metadata(dir.join(file)).unwrap_or_else(|e| panic!("{file}: {e}"));
        assert!(meta.len() > 100, "{file} is nearly empty");
    }
    let marked = |key: &str| {
        stdout
            .lines()
            .find(|l| l.contains(key))
            .unwrap_or_else(|| panic!("no {key} in {stdout}"))
            .starts_with('*')
    };
    assert!(marked("controller.position_sign"), "{stdout}");
    assert!(marked("plant.cart.servo_gain"), "{stdout}");
    assert!(!marked("controller.angle_sign"), "{stdout}");
    assert!(!marked("plant.cart.servo_time_constant_s"), "{stdout}");
    let found = rig::Config::load(Some(&dir.join("identified.toml"))).unwrap();
    // The length is right to 0.02 % (its σ, from a swing with no encoder noise, is smaller
    // than what the finite-amplitude correction leaves: it may be marked).
    let length = found.plant.cart.length_m;
    assert!((length - 0.225).abs() < 0.225 * 2e-4, "{length}");
    assert_eq!(found.controller.position_sign, -1.0);
    assert!(
        (found.plant.cart.servo_gain - 0.8).abs() < 0.01,
        "{:?}",
        found.plant.cart
    );
    // The configuration identify ran from, not the hanging one it ran with.
    assert_eq!(found.scenario.initial_angle_deg, 0.0);
    let design = controller(&["design", "--config", s(&dir.join("identified.toml"))]);
    let text = String::from_utf8_lossy(&design.stdout);
    assert!(
        design.status.success(),
        "{}",
        String::from_utf8_lossy(&design.stderr)
    );
    assert!(text.contains("the loop's gain with"), "{text}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap();
    assert!(
        report["identified"]["servo"]["gain"]["sigma"]
            .as_f64()
            .unwrap()
            > 0.0
    );
    assert!(report["record"]["cycles"].as_u64().unwrap() > 1000);
    let differs = report["differs"].as_array().unwrap();
    assert!(
        differs.iter().any(|d| d == "plant.cart.servo_gain"),
        "{report:#}"
    );
}

#[test]
fn a_rig_that_does_not_move_is_named_and_safe_stopped() {
    let (out, dir) = identify("still", "", &["--truth", "cart.servo_gain=1e-6"]);
    fails_with(&out, &dir, "the rig does not move");
}

#[test]
fn a_silent_encoder_is_named() {
    let config = "[[encoders.faults]]\nkind = \"silent\"\nencoder = \"pendulum\"\nat_s = 0.0\nduration_s = 1000.0\n";
    let (out, dir) = identify("silent", config, &[]);
    fails_with(&out, &dir, "encoder node 3: no position");
}

#[test]
fn a_travel_too_short_for_the_procedure_is_named() {
    let (out, dir) = identify("short", "[identify]\ntravel = 0.005\n", &[]);
    fails_with(&out, &dir, "the position left the travel");
}
