//! `controller identify` on a real vcan0: the emulators run a cart unlike the model (T 25 ms,
//! K 0.8, a 20 mm/s demand offset, the cart encoder reversed, l 0.30 m), the controller
//! identifies it with the model's own configuration, and `controller run` with what it wrote
//! balances the same emulators and follows document 000's 0.1 m step.
//!
//! Nothing here is judged on timing: the VM wakes programs late by milliseconds, and the run
//! is judged on where the cart ends. What the guest does to the record, and what keeps it out
//! of the fits:
//! - SYNCs late and skipped: the fits take the record at the instants it was sampled (each
//!   cycle's SYNC), so they do not bend the time axis.
//! - A drive emulator that runs behind (its plant states up to 350 ms late in a slow guest):
//!   the plant link stamps each state with the instant it was true, and the encoder emulator
//!   waits up to a quarter of the period for the states its SYNC is still owed. Before, with
//!   the states placed at their receipt, T came out 40–54 ms; the samples are now within
//!   64 µm of the truth at p90 (4.4 mm before).
//! - An encoder answer after the next SYNC (one SYNC in fifteen in a slow guest, whose SYNCs
//!   came 4 to 17 ms apart): that cycle holds the value before, the next one takes the late
//!   answer as its own, and a CiA 406 TPDO carries no SYNC counter to tell. Both rows weigh
//!   nothing in the fits; with them T came out 18.6 and 24.2 ms.
//!
//! Three runs after all three: T 24.46, 23.72 and 24.88 ms (−2.2, −5.1, −0.5 %), dead time
//! 9.8–10.7 ms, K 0.7995–0.8001, demand offset 20.00–20.01 mm/s, l 0.29999–0.30005 m, both
//! signs right every time; seven later runs T 24.47–25.53 ms (−2.1 to +2.1 %), judged to 5 %.
//! At the VM profile's 20 ms (a slower host): +3.6, −1.4 and +7.2 %, judged to 10 % there.
//!
//! What is left of T's shortfall is the drive emulator's: it applies a SYNC's target from the
//! start of the 1 ms physics step the SYNC falls in, up to a step early, and SYNCs fall
//! anywhere in a step here. A drive that takes the old target up to the SYNC's instant and
//! the new one after (the step split at it) gave T 25.02 ms, K 0.79999, l 0.30002 m. In
//! virtual time the SYNC reaches the drive some 50 µs after the step's start, so that drive
//! moves every simulated figure too; it is not in.
//!
//! The overlay run needs the plant link's states timed just before each SYNC and read to
//! second order (see `vcan-tests/vm.toml`): with states up to 10 ms old read to first order,
//! the identified loop (T = 25 ms) oscillated at half the sample rate and lost the pendulum.

use std::time::Duration;

use vcan_tests::TestDir;
use vcan_tests::process::{Proc, run_ok};
use vcan_tests::rig::{self, BASE_PROFILE_VAR, DRIVE, ENCODERS, Rig, RigSpec, layered_config};

use crate::util::{assert_exit, assert_final_cart, assert_peak_angle, tail, truth_between};

/// The emulated rig: document 000's model with this truth.
const TRUTH: &str = "
[truth]
cart_encoder_direction = -1
[truth.cart]
servo_time_constant_s = 0.025
servo_gain = 0.8
velocity_bias_m_s = 0.02
length_m = 0.30
";
const TRUE_TIME_CONSTANT_S: f64 = 0.025;
const TRUE_GAIN: f64 = 0.8;
const TRUE_DEMAND_BIAS_M_S: f64 = 0.02;
const TRUE_LENGTH_M: f64 = 0.30;
/// The model's servo gain (the default configuration's), which the experiment's commands went
/// through.
const MODEL_GAIN: f64 = 1.0;

const STEP_M: f64 = 0.1;
/// When the overlay's scenario steps the reference (document 000's 3 s), after enabling.
const STEP_AT: Duration = Duration::from_secs(3);
/// How long the run balances after the step before the cart is judged.
const BALANCE: Duration = Duration::from_secs(10);
const ANGLE_LIMIT_DEG: f64 = 5.0;
const FINAL_TOLERANCE_M: f64 = 0.005;

/// The suite's base profile (the VM's looser deadlines), as the rig lays it under every
/// configuration: the controller's configurations get it too.
fn base_profile() -> String {
    match std::env::var_os(BASE_PROFILE_VAR) {
        Some(path) if !path.is_empty() => std::fs::read_to_string(&path)
            .unwrap_or_else(|e| panic!("{BASE_PROFILE_VAR}={}: {e}", path.to_string_lossy())),
        _ => String::new(),
    }
}

/// A number at `path` (keys, then indices as strings) of `report`.
fn number(report: &serde_json::Value, path: &[&str]) -> f64 {
    path.iter()
        .fold(report, |v, key| &v[*key])
        .as_f64()
        .unwrap_or_else(|| panic!("report.json has no number at {path:?}"))
}

vcan_test!(
    identify_measures_a_cart_unlike_its_model_and_the_overlay_balances_it,
    |dir| {
        let base = base_profile();
        // 1. The experiment: the emulators run the truth with the pendulum hanging.
        // The drive publishes the true state as the suite's profile says. In the VM that is once
        // per cycle, timed 2–3 ms before each SYNC and read to second order, as in the overlay
        // run. (Published at the physics rate there, the plant link's 1000 frames a second
        // loaded the emulated guest so much that the fit came out T = 44 ms, K = 0.90 where the
        // rig has 25 ms and 0.8.)
        let hanging = format!("{TRUTH}\n[scenario]\ninitial_angle_deg = 180.0\n");
        let mut rig = Rig::new(
            dir,
            RigSpec {
                config: Some(hanging),
                ..RigSpec::default()
            },
        );
        rig.start_drive();
        rig.start_encoders();
        std::thread::sleep(Duration::from_millis(500));
        let out = dir.join("identify");
        let mut identify = vcan_tests::env::program("controller");
        identify.args(["identify", "--iface", &rig.spec.control, "--out"]);
        identify.arg(&out);
        if !base.is_empty() {
            // The model's default configuration, with the VM's deadlines.
            let model = layered_config(&base, "").unwrap_or_else(|e| panic!("{e}"));
            identify
                .arg("--config")
                .arg(dir.write("model.toml", &model));
        }
        identify.env("RUST_LOG", "info");
        let summary = run_ok(identify, Duration::from_secs(180));
        eprintln!("controller identify:\n{summary}");
        rig.hold(Duration::from_millis(100), &[DRIVE, ENCODERS]);
        let recording = rig.stop();
        for name in [DRIVE, ENCODERS] {
            assert_exit(&recording, name, 0);
        }

        let text = std::fs::read_to_string(out.join("report.json"))
            .unwrap_or_else(|e| panic!("{}: {e}", out.join("report.json").display()));
        let report: serde_json::Value =
            serde_json::from_str(&text).unwrap_or_else(|e| panic!("report.json: {e}"));
        let id = |path: &[&str]| number(&report["identified"], path);
        let time_constant = id(&["servo", "time_constant_s", "value"]);
        let gain = id(&["servo", "gain", "value"]);
        // The fitted bias is a velocity at the cart; the drive added its offset to the demand
        // the commands made through the model's gain.
        let demand_bias = id(&["servo", "bias", "value"]) / gain * MODEL_GAIN;
        let length = id(&["length_m", "value"]);
        let position_sign = id(&["position_sign"]);
        let angle_sign = id(&["angle_sign"]);
        for (what, got, want) in [
            (
                "servo time constant T, s",
                time_constant,
                TRUE_TIME_CONSTANT_S,
            ),
            ("servo gain K, m/s per u", gain, TRUE_GAIN),
            ("demand offset, m/s", demand_bias, TRUE_DEMAND_BIAS_M_S),
            ("pendulum length l, m", length, TRUE_LENGTH_M),
            ("position sign", position_sign, -1.0),
            ("angle sign", angle_sign, 1.0),
        ] {
            eprintln!("[identify] {what}: identified {got:.5}, truth {want:.5}");
        }
        let relative = |got: f64, want: f64| ((got - want) / want).abs();
        // T to 5 % where the loop samples the 25 ms lag every 10 ms. At the VM profile's 20 ms
        // half as many samples fall in it: the simulated rig gives +2.5 % there, and three VM
        // runs gave +3.6, −1.4 and +7.2 %, so there it is held to 10 %.
        let ts = recording.timing().ts;
        let t_tolerance = if ts > Duration::from_millis(10) {
            0.10
        } else {
            0.05
        };
        assert!(
            relative(time_constant, TRUE_TIME_CONSTANT_S) <= t_tolerance,
            "T = {time_constant} s, truth {TRUE_TIME_CONSTANT_S} s (±{:.0} % at Ts = {ts:?})",
            t_tolerance * 100.0
        );
        assert!(
            relative(gain, TRUE_GAIN) <= 0.05,
            "K = {gain}, truth {TRUE_GAIN} (±5 %)"
        );
        assert!(
            (demand_bias - TRUE_DEMAND_BIAS_M_S).abs() <= 0.002,
            "demand offset {demand_bias} m/s, truth {TRUE_DEMAND_BIAS_M_S} m/s (±2 mm/s)"
        );
        assert!(
            relative(length, TRUE_LENGTH_M) <= 0.05,
            "l = {length} m, truth {TRUE_LENGTH_M} m (±5 %)"
        );
        assert_eq!(position_sign, -1.0, "the cart encoder counts backwards");
        assert_eq!(
            angle_sign, 1.0,
            "the pendulum encoder counts the model's way"
        );

        // 2. The run: the same emulators, the pendulum upright; the controller with what
        // identification wrote, and integral action.
        balance_with_the_overlay(&out.join("identified.toml"));
    }
);

/// `controller run` with `identified` (integral action on) against the truth's emulators: it
/// balances and follows the 0.1 m step to within 5 mm after 10 s.
fn balance_with_the_overlay(identified: &std::path::Path) {
    let dir = TestDir::new(module_path!(), "identify-overlay-run");
    let overlay = std::fs::read_to_string(identified)
        .unwrap_or_else(|e| panic!("{}: {e}", identified.display()));
    let run_config = layered_config(&overlay, "[controller]\nintegral = true\n")
        .unwrap_or_else(|e| panic!("{e}"));
    let run_path = dir.write("run.toml", &run_config);
    let mut rig = Rig::new(
        &dir,
        RigSpec {
            config: Some(TRUTH.to_owned()),
            ..RigSpec::default()
        },
    );
    rig.start_drive();
    rig.start_encoders();
    let mut command = vcan_tests::env::program("controller");
    command.args(["run", "--iface", &rig.spec.control, "--config"]);
    command.arg(&run_path);
    command.env("RUST_LOG", "info");
    let mut controller = Proc::spawn("controller", command, dir.path());
    let log = rig.wait_balancing();
    let nodes = rig.spec.nodes;
    let t0 = rig::enabled_at(&log, &nodes).expect("operation enabled");
    let end = t0 + STEP_AT + BALANCE;
    let until = end.saturating_sub(rig::wall_now());
    rig.hold(until, &[DRIVE, ENCODERS]);
    controller.assert_running("after balancing with the identified configuration");
    let stopped_at = rig::wall_now();
    let status = controller.stop(Duration::from_secs(10));
    let recording = rig.stop();
    assert_eq!(
        status.code(),
        Some(0),
        "controller run with the overlay: {status}\n{}",
        tail(&controller.stderr_text(), 30)
    );

    let enabled = rig::enabled_at(&recording.control, &nodes).expect("operation enabled");
    let states = truth_between(&recording, enabled, stopped_at);
    let start_m = states[0].cart_m();
    assert_peak_angle("identify overlay run", &states, enabled, ANGLE_LIMIT_DEG);
    assert_final_cart(
        "identify overlay run",
        &states,
        end,
        start_m + STEP_M,
        FINAL_TOLERANCE_M,
    );
    for name in [DRIVE, ENCODERS] {
        assert_exit(&recording, name, 0);
    }
}
