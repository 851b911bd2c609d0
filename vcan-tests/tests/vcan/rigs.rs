//! Three rigs on vcan0 as three `controller run --rig K` processes, their nodes served by one
//! drive emulator and one encoder emulator (`--rigs 3`) sharing vcan1 as the plant link: every
//! rig balances 20 s upright and follows the +0.1 m step, each judged on its own ground truth
//! (plant-link ID 0x010 + K): the pendulum never beyond ±5°, the cart within 5 mm of its target.

use std::time::Duration;

use vcan_tests::canopen::rig_truth;
use vcan_tests::configs;
use vcan_tests::rig::{self, DRIVE, ENCODERS, RIG_CONTROLLERS, Rig, RigSpec};

/// Five rig programs and two candumps share the emulated guest's two CPUs, and a controller or
/// an emulator stalls for longer than the suite's profile forgives (drives took a controller
/// silent for 10 periods for a dead one, EMCY 0x8250; a controller lost an encoder whose
/// heartbeats, from the emulator serving six encoders, came 382 ms apart while its TPDOs kept
/// coming): the drives wait 50 periods for a command, the controllers 8 cycles for an encoder,
/// every consumer 1 s for a heartbeat.
const STALL_TOLERANT: &str = "[timing]\nrpdo_timeout_periods = 50\nheartbeat_timeout_ms = 1000\n\
                              [controller]\nstale_cycles = 8\n";

use crate::util::{assert_exit, assert_final_cart, assert_peak_angle};

const RIGS: usize = 3;
const UPRIGHT: Duration = Duration::from_secs(20);
const STEP_M: f64 = 0.1;
/// Time the step response gets before the final position is judged (document 000: ~4 s).
const SETTLE: Duration = Duration::from_secs(10);
const ANGLE_LIMIT_DEG: f64 = 5.0;
const FINAL_TOLERANCE_M: f64 = 0.005;

vcan_test!(three_rigs_as_three_controllers_all_balance, |dir| {
    let spec = RigSpec {
        config: Some(format!(
            "{}\n{STALL_TOLERANT}",
            configs::steps(&[(STEP_M, UPRIGHT.as_secs_f64())])
        )),
        ..RigSpec::default()
    };
    let mut rig = Rig::new(dir, spec);
    rig.start_rigs(RIGS);
    let nodes: Vec<_> = (0..RIGS as u8).map(|k| rig.rig_nodes(k)).collect();
    let log = rig.wait_all_balancing(&nodes);
    // Each rig's reference starts when its own drive is enabled; the last rig's step ends last.
    let t0: Vec<Duration> = nodes
        .iter()
        .map(|n| rig::enabled_at(&log, n).expect("operation enabled"))
        .collect();
    let end: Vec<Duration> = t0.iter().map(|&t| t + UPRIGHT + SETTLE).collect();
    let last_end = end.iter().copied().max().expect("rigs");
    let must_run: Vec<&str> = RIG_CONTROLLERS[..RIGS]
        .iter()
        .copied()
        .chain([DRIVE, ENCODERS])
        .collect();
    rig.hold(last_end.saturating_sub(rig::wall_now()), &must_run);
    let stopped_at = rig::wall_now();
    let recording = rig.stop();

    let mut figures = Vec::new();
    for (k, n) in nodes.iter().enumerate() {
        let tag = format!("rig {k}");
        let states: Vec<_> = rig_truth(&recording.plant, k as u8)
            .into_iter()
            .filter(|t| t.time >= t0[k] && t.time < stopped_at)
            .collect();
        assert!(
            states.len() >= 1000,
            "[{tag}] only {} plant states (drive {}, plant-link ID {:#05x})",
            states.len(),
            n.drive,
            0x010 + k
        );
        let start_m = states[0].cart_m();
        let peak = assert_peak_angle(&tag, &states, t0[k], ANGLE_LIMIT_DEG);
        let final_m = assert_final_cart(&tag, &states, end[k], start_m + STEP_M, FINAL_TOLERANCE_M);
        figures.push((k, n.drive, peak, (final_m - start_m - STEP_M) * 1e3));
    }
    for (k, drive, peak, error_mm) in figures {
        eprintln!(
            "[rigs] rig {k} (drive {drive}): peak |angle| {peak:.3}°, final cart error \
             {error_mm:+.2} mm"
        );
    }
    for name in &must_run {
        assert_exit(&recording, name, 0);
    }
});
