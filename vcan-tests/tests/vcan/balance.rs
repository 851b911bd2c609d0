//! Balance for 30 s upright, then the +0.1 m step: the cart ends within 5 mm of the target and
//! the pendulum never leaves ±5° (ground truth from the plant link's candump log) — on the
//! default rig and on a drive that leaves the factory with its vendor's mapping.

use std::time::Duration;

use vcan_tests::canopen::position_value;
use vcan_tests::configs;
use vcan_tests::rig::{self, ALL, Rig, RigSpec};

use crate::util::{assert_exit, assert_final_cart, assert_peak_angle, secs, truth_between};

const UPRIGHT: Duration = Duration::from_secs(30);
const STEP_M: f64 = 0.1;
/// Time the step response gets before the final position is judged (document 000: ~4 s).
const SETTLE: Duration = Duration::from_secs(10);
const ANGLE_LIMIT_DEG: f64 = 5.0;
const FINAL_TOLERANCE_M: f64 = 0.005;
/// Cart encoder resolution (default catalogue: 10 µm per count).
const CART_M_PER_COUNT: f64 = 10e-6;

vcan_test!(balances_30_s_upright_then_follows_a_0_1_m_step, |dir| {
    balance_and_step(dir, "");
});

// A drive as a vendor ships it (controlword alone in RPDO1, the target in RPDO2, statusword
// alone in TPDO1 on change, the actuals on a timer, no heartbeat): the controller commissions
// it at boot and the rig balances as well as the default one.
vcan_test!(
    a_drive_with_its_vendors_factory_mapping_balances_and_follows_the_step,
    |dir| {
        balance_and_step(dir, "[drive]\nfactory = \"vendor\"\n");
    }
);

// The constrained predictive law (`controller.law = "mpc"`, `[controller.mpc]` as configured)
// balances the same step; the controller's lines about the law, with its wall-clock solve times
// per cycle, are printed for the record. At Ts = 40 ms with 5 stages: the emulated CPU's floating
// point is slow (a 10-stage solve that takes 1 ms on the host took 29–66 ms in the guest; 5
// stages take 0.4 ms on the host), and a command must reach the drive before the next SYNC.
vcan_test!(mpc_balances_30_s_upright_then_follows_a_0_1_m_step, |dir| {
    balance_and_step(
        dir,
        "[timing]\nsample_period_s = 0.04\n[drive]\nplant_state_every = 40\n\
         [controller]\nlaw = \"mpc\"\n[controller.mpc]\nhorizon = 5\n",
    );
});

/// 30 s upright, then the step, judged from the plant link's ground truth; `extra` is laid
/// over the rig's configuration.
fn balance_and_step(dir: &vcan_tests::TestDir, extra: &str) {
    let spec = RigSpec {
        config: Some(format!(
            "{}\n{extra}",
            configs::steps(&[(STEP_M, UPRIGHT.as_secs_f64())])
        )),
        ..RigSpec::default()
    };
    let mut rig = Rig::start(dir, spec);
    let nodes = rig.spec.nodes;
    let log = rig.wait_balancing();
    // The reference's time starts when the drive is enabled and balancing begins.
    let t0 = rig::enabled_at(&log, &nodes).expect("operation enabled");
    let step_at = t0 + UPRIGHT;
    let end = step_at + SETTLE;
    rig.hold(end.saturating_sub(rig::wall_now()), &ALL);
    let stopped_at = rig::wall_now();
    let recording = rig.stop();

    let enabled = rig::enabled_at(&recording.control, &nodes).expect("operation enabled");
    let states = truth_between(&recording, enabled, stopped_at);
    let start_m = states[0].cart_m();
    assert_peak_angle("balance", &states, t0, ANGLE_LIMIT_DEG);

    // Upright phase: the cart stays near where it started.
    let upright: Vec<_> = states
        .iter()
        .filter(|t| {
            t.time >= enabled + Duration::from_secs(2) && t.time + Duration::from_secs(1) < step_at
        })
        .collect();
    let drift = upright
        .iter()
        .map(|t| (t.cart_m() - start_m).abs())
        .fold(0.0, f64::max);
    eprintln!(
        "[balance] upright: cart within {:.2} mm of its start",
        drift * 1e3
    );
    assert!(
        drift < 0.02,
        "cart wandered {:.1} mm while balancing upright",
        drift * 1e3
    );

    // The step: the cart ends within 5 mm of start + 0.1 m.
    assert_final_cart("balance", &states, end, start_m + STEP_M, FINAL_TOLERANCE_M);
    let moved = states
        .iter()
        .find(|t| t.cart_m() - start_m > STEP_M / 2.0)
        .expect("the cart never moved half the step");
    assert!(
        moved.time > step_at - Duration::from_millis(500),
        "the cart moved {:.2} s before the step",
        secs(moved.time, step_at)
    );

    // The controller saw the same: the cart's last encoder frame agrees with the ground truth
    // of its instant (the cart may still creep after `end`).
    let last = recording
        .control
        .with_id(nodes.cart_tpdo1())
        .filter(|r| r.time < stopped_at)
        .last()
        .expect("a cart encoder TPDO");
    let encoder = position_value(last).expect("a 4-byte cart encoder TPDO");
    let encoder_m = f64::from(encoder) * CART_M_PER_COUNT;
    let then_m = states
        .iter()
        .rev()
        .find(|t| t.time <= last.time)
        .expect("a plant state before the last encoder frame")
        .cart_m();
    // An incremental encoder counts from where the cart was at power-on: where it started.
    assert!(
        (encoder_m - (then_m - start_m)).abs() < 0.001,
        "cart encoder {:.3} mm vs ground truth {:.3} mm from the start",
        encoder_m * 1e3,
        (then_m - start_m) * 1e3
    );

    if recording.config.controller.law == ::rig::Law::Mpc {
        let output = recording
            .outputs
            .get(rig::CONTROLLER)
            .map_or("", String::as_str);
        for line in output
            .lines()
            .filter(|l| l.contains("mpc") || l.contains("solve"))
        {
            eprintln!("[balance] controller: {line}");
        }
        // The shell's wall-clock solve times (p50 / p99 / max against half Ts) end the line.
        assert!(
            output
                .lines()
                .any(|l| l.starts_with("controller: mpc: ") && l.contains("solve time per cycle")),
            "no solve times in the controller's output:\n{output}"
        );
    }
    for name in ALL {
        assert_exit(&recording, name, 0);
    }
}
