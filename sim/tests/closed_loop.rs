//! Whole closed-loop runs on the simulated bus: controller, drive emulator and encoder emulator
//! as in `controller sim`, in virtual time. Every figure is read from the ground truth of the
//! plant link or from the frames on the control bus, not from the controller's own telemetry,
//! unless the test is about the telemetry.

use std::time::Duration;

use controller::control::supervisor::StopCause;
use controller::telemetry::Phase;
use protocol::catalogue::Message;
use sim::{self, Emulator, SimOptions, SimOutcome};

/// Document 000's rig with the given changes, validated like a file would be.
fn config(change: impl FnOnce(&mut rig::Config)) -> rig::Config {
    let mut c = rig::Config::default();
    change(&mut c);
    c.apply_plant_defaults();
    c.sync_catalogue_timing().expect("timing");
    c.validate().expect("valid configuration");
    c
}

fn run(c: &rig::Config, options: SimOptions) -> SimOutcome {
    sim::run(c, &options).expect("the simulated rig boots and runs")
}

/// True (time since the first state, position, angle) of the plant while the loop balanced.
fn truth(out: &SimOutcome) -> Vec<(f64, f64, f64)> {
    let t0 = out
        .truth
        .first()
        .map(|(t, _)| t.as_secs_f64())
        .unwrap_or(0.0);
    let boot = out.boot_time.map_or(0.0, |d| d.as_secs_f64());
    let end = boot
        + out
            .rows
            .iter()
            .filter(|r| r.phase == Phase::Balancing)
            .map(|r| r.time_s)
            .fold(0.0, f64::max);
    out.truth
        .iter()
        .map(|(t, s)| (t.as_secs_f64() - t0, s.position[0], s.position[1]))
        .filter(|(t, _, _)| *t <= end)
        .collect()
}

fn max_abs(values: impl Iterator<Item = f64>) -> f64 {
    values.fold(0.0, |m, v| m.max(v.abs()))
}

/// Time (bus time, s) of the first command frame with the quick-stop controlword.
fn first_quick_stop(c: &rig::Config, out: &SimOutcome) -> Option<f64> {
    sim::commands(c, &out.control_frames)
        .into_iter()
        .find(|(_, cw, _)| cw & 0x0087 == 0x0002 || cw & 0x0082 == 0x0000)
        .map(|(t, _, _)| t.as_secs_f64())
}

/// Bus time (s) of the last TPDO of the pendulum encoder.
fn last_pendulum_frame(c: &rig::Config, out: &SimOutcome) -> Option<f64> {
    out.control_frames
        .iter()
        .rev()
        .find(|r| {
            matches!(
                c.catalogue.classify::<bus::Frame>(&r.frame),
                Message::PendulumEncoder { .. }
            )
        })
        .map(|r| r.timestamp.as_secs_f64())
}

#[test]
fn cart_balances_for_60_simulated_seconds() {
    let c = config(|c| {
        c.scenario.steps.clear();
        c.scenario.duration_s = 60.0;
    });
    let out = run(&c, SimOptions::default());
    assert_eq!(out.stop, StopCause::Requested);
    assert!(out.cycles >= 6000, "{} cycles", out.cycles);
    let after_release: Vec<_> = truth(&out)
        .into_iter()
        .filter(|(t, _, _)| *t > 1.0)
        .collect();
    assert!(after_release.len() > 50_000);
    let max_angle = max_abs(after_release.iter().map(|s| s.2)).to_degrees();
    let max_x = max_abs(after_release.iter().map(|s| s.1));
    assert!(max_angle < 0.2, "pendulum reached {max_angle}°");
    assert!(max_x < 0.005, "cart reached {max_x} m");
}

#[test]
fn document_000_step_settles_within_5_s_without_offset() {
    let c = config(|_| {});
    let out = run(&c, SimOptions::default());
    let s = &out.summary;
    assert_eq!(s.step_size, Some(0.1));
    let settling = s.settling_time_s.expect("the step settles");
    assert!(settling < 5.0, "2 % settling time {settling} s");
    assert!(
        s.final_error.abs() < 0.002,
        "final error {} m",
        s.final_error
    );
    // Document 000: peak controller output about +0.1, no saturation.
    assert!(
        s.max_abs_u > 0.05 && s.max_abs_u < 0.2,
        "peak |u| {}",
        s.max_abs_u
    );
    assert_eq!(s.saturated_s, 0.0);
}

#[test]
fn rotary_plant_balances_with_the_project_dlqr_and_the_documents_k() {
    for gain in [vec![], vec![-5.0, 86.7103, -2.7431, 11.5722]] {
        let c = config(|c| {
            c.plant.kind = rig::PlantKind::Rotary;
            c.scenario.steps.clear();
            c.scenario.duration_s = 20.0;
            c.scenario.initial_angle_deg = 3.0;
            c.controller.gain = gain.clone();
        });
        let out = run(&c, SimOptions::default());
        assert_eq!(out.stop, StopCause::Requested, "gain {gain:?}");
        let late: Vec<_> = truth(&out)
            .into_iter()
            .filter(|(t, _, _)| *t > 10.0)
            .collect();
        let max_alpha = max_abs(late.iter().map(|s| s.2)).to_degrees();
        assert!(
            max_alpha < 0.5,
            "gain {gain:?}: pendulum at {max_alpha}° after 10 s"
        );
    }
}

/// RMS true arm error over the last 5 s and the 2 % settling time of the rotary plant's 0.5 rad
/// arm step (at 3 s, from 3°, 15 s) with `estimator`.
fn rotary_arm_step(estimator: rig::Estimator) -> (f64, Option<f64>) {
    let c = config(|c| {
        c.plant.kind = rig::PlantKind::Rotary;
        c.controller.estimator = estimator;
        c.scenario.steps = vec![rig::Step {
            value: 0.5,
            at_s: 3.0,
        }];
        c.scenario.duration_s = 15.0;
        c.scenario.initial_angle_deg = 3.0;
    });
    let out = run(&c, SimOptions::default());
    assert_eq!(out.stop, StopCause::Requested, "{estimator:?}");
    let states = truth(&out);
    let end = states.last().map_or(0.0, |s| s.0);
    let late: Vec<f64> = states
        .iter()
        .filter(|s| s.0 > end - 5.0)
        .map(|s| s.1 - 0.5)
        .collect();
    let rms = (late.iter().map(|e| e * e).sum::<f64>() / late.len() as f64).sqrt();
    (rms, out.summary.settling_time_s)
}

#[test]
fn the_kalman_filter_holds_the_rotary_arm_as_close_as_finite_differences() {
    // A still pendulum reads up to half a count off upright; without the filter's bias state
    // the arm rested 14 mrad off (19 mrad RMS) and never entered the 2 % band.
    let (kalman_rms, kalman_settling) = rotary_arm_step(rig::Estimator::Kalman);
    let (fd_rms, fd_settling) = rotary_arm_step(rig::Estimator::FiniteDifference);
    let fd_settling = fd_settling.expect("finite differences settle");
    let kalman_settling = kalman_settling.expect("the Kalman filter's arm settles");
    assert!(
        kalman_rms <= fd_rms,
        "RMS arm error: Kalman {kalman_rms} rad, finite differences {fd_rms} rad"
    );
    assert!(
        kalman_settling <= fd_settling,
        "2 % settling: Kalman {kalman_settling} s, finite differences {fd_settling} s"
    );
}

#[test]
fn integral_action_removes_the_offset_of_a_servo_bias_and_gain_error() {
    let biased = |integral| {
        config(|c| {
            c.truth.cart.velocity_bias_m_s = Some(0.03);
            c.truth.cart.servo_gain = Some(1.3 * c.plant.cart.servo_gain);
            c.controller.integral = integral;
            c.scenario.duration_s = 15.0;
        })
    };
    let without = run(&biased(false), SimOptions::default());
    let with = run(&biased(true), SimOptions::default());
    assert!(
        without.summary.final_error.abs() > 0.01,
        "no LQI: {}",
        without.summary.final_error
    );
    assert!(
        with.summary.final_error.abs() < 0.001,
        "LQI: {}",
        with.summary.final_error
    );
}

#[test]
fn silent_encoder_stops_the_loop_within_three_periods() {
    let c = config(|c| {
        c.scenario.steps.clear();
        c.encoders.faults = vec![rig::SensorFault::Silent {
            encoder: rig::EncoderRole::Pendulum,
            at_s: 2.0,
            duration_s: 5.0,
        }];
    });
    let out = run(&c, SimOptions::default());
    assert!(
        matches!(out.stop, StopCause::StaleEncoder { node: 3, .. }),
        "{:?}",
        out.stop
    );
    let last = last_pendulum_frame(&c, &out).unwrap();
    let stop = first_quick_stop(&c, &out).expect("a quick stop on the bus");
    // Stale for more than two cycles: the third empty cycle stops at its compute deadline (Ts/2).
    assert!(
        stop > last && stop - last <= 0.035 + 0.002,
        "stop {:.4} s after the last frame",
        stop - last
    );
}

#[test]
fn a_large_kick_hits_the_angle_limit() {
    let c = config(|c| {
        c.scenario.steps.clear();
        c.controller.u_max = 0.5;
        c.scenario.kicks = vec![rig::Kick {
            at_s: 1.0,
            delta_rad_s: 6.0,
        }];
    });
    let out = run(&c, SimOptions::default());
    assert!(
        matches!(out.stop, StopCause::AngleLimit { .. }),
        "{:?}",
        out.stop
    );
}

#[test]
fn the_rail_limit_faults_the_drive_and_its_emergency_stops_the_loop() {
    let c = config(|c| {
        c.controller.soft_limit = 0.8;
        c.scenario.steps = vec![rig::Step {
            value: 0.6,
            at_s: 1.0,
        }];
    });
    let out = run(&c, SimOptions::default());
    assert_eq!(
        out.stop,
        StopCause::Emergency {
            node: 1,
            code: 0xFF00
        }
    );
}

#[test]
fn the_soft_travel_limit_stops_the_loop() {
    let c = config(|c| {
        c.scenario.steps = vec![rig::Step {
            value: 0.47,
            at_s: 1.0,
        }]
    });
    let out = run(&c, SimOptions::default());
    assert!(
        matches!(out.stop, StopCause::TravelLimit { .. }),
        "{:?}",
        out.stop
    );
}

#[test]
fn a_vanished_drive_is_a_lost_heartbeat() {
    let c = config(|c| c.scenario.steps.clear());
    let out = run(
        &c,
        SimOptions {
            kill: vec![(Emulator::Drive, Duration::from_secs(3))],
            ..Default::default()
        },
    );
    assert_eq!(out.stop, StopCause::HeartbeatLost { node: 1 });
    // Heartbeat consumer time 350 ms, checked once per cycle.
    let last_row = out.rows.last().unwrap().time_s;
    let kill_loop_time = 3.0 - out.boot_time.unwrap().as_secs_f64();
    assert!(
        last_row - kill_loop_time < 0.35 + 0.1 + 0.02,
        "stopped {} s after the kill",
        last_row - kill_loop_time
    );
}

#[test]
fn a_decimated_plant_link_changes_nothing_the_controller_sees() {
    // The drive publishes every tenth physics step and the newest state whenever it runs: the
    // encoders sample exactly the states they would with every step published.
    for kind in [rig::PlantKind::Cart, rig::PlantKind::Rotary] {
        let every_step = config(|c| c.plant.kind = kind);
        let tenth = config(|c| {
            c.plant.kind = kind;
            c.drive.plant_state_every = 10;
        });
        let (a, b) = (
            run(&every_step, SimOptions::default()),
            run(&tenth, SimOptions::default()),
        );
        assert_eq!(a.rows, b.rows, "{kind:?}: telemetry");
        assert!(
            b.truth.len() * 3 < a.truth.len(),
            "{kind:?}: {} vs {} plant states",
            b.truth.len(),
            a.truth.len()
        );
    }
}

/// A drive that reboots (killed at 3 s, a fresh one powered on at 3.2 s) within a heartbeat
/// consumer time long enough not to count as lost.
fn rebooting_drive(re_enable: bool) -> SimOutcome {
    let c = config(|c| {
        c.scenario.steps.clear();
        c.scenario.duration_s = 8.0;
        c.timing.heartbeat_timeout_ms = 2000;
        c.controller.re_enable = re_enable;
    });
    run(
        &c,
        SimOptions {
            kill: vec![(Emulator::Drive, Duration::from_secs(3))],
            restart: vec![(Emulator::Drive, Duration::from_millis(3200))],
            ..Default::default()
        },
    )
}

#[test]
fn a_rebooted_drive_stops_the_loop_unless_re_enable_is_set() {
    let out = rebooting_drive(false);
    assert_eq!(out.stop, StopCause::NodeRebooted { node: 1 });
    let last_row = out.rows.last().unwrap().time_s;
    let reboot_loop_time = 3.2 - out.boot_time.unwrap().as_secs_f64();
    assert!(
        last_row < reboot_loop_time + 0.6,
        "the loop went on {} s after the reboot",
        last_row - reboot_loop_time
    );
}

#[test]
fn a_rebooted_drive_is_configured_and_enabled_again_with_re_enable() {
    let out = rebooting_drive(true);
    assert_eq!(out.stop, StopCause::Requested, "ran to its end");
    // Balancing, then enabling again after the reboot, then balancing to the requested stop.
    let phases: Vec<Phase> = out
        .rows
        .iter()
        .map(|r| r.phase)
        .fold(Vec::new(), |mut v, p| {
            if v.last() != Some(&p) {
                v.push(p);
            }
            v
        });
    assert_eq!(
        phases,
        [
            Phase::Enabling,
            Phase::Balancing,
            Phase::Enabling,
            Phase::Balancing,
            Phase::Stopped,
        ],
        "phases of the run"
    );
    let again = out
        .rows
        .iter()
        .rposition(|r| r.phase == Phase::Enabling)
        .unwrap();
    let enabled_again_at = out.rows[again + 1].time_s;
    let reboot_loop_time = 3.2 - out.boot_time.unwrap().as_secs_f64();
    assert!(
        enabled_again_at > reboot_loop_time && enabled_again_at < reboot_loop_time + 0.5,
        "enabled again {} s after the reboot",
        enabled_again_at - reboot_loop_time
    );
    // The fresh drive's pendulum (upright at power-on) is balanced to the end of the run.
    let last = out.truth.last().unwrap().1;
    assert!(
        last.position[1].abs() < 2f64.to_radians(),
        "angle at the end {}",
        last.position[1]
    );
    let late: Vec<_> = out
        .rows
        .iter()
        .filter(|r| r.time_s > enabled_again_at + 1.0)
        .collect();
    assert!(
        late.len() > 200,
        "{} balancing rows after the re-enable",
        late.len()
    );
}

#[test]
fn interrupt_stops_cleanly_and_the_drive_comes_to_rest() {
    let c = config(|c| c.scenario.steps.clear());
    let out = run(
        &c,
        SimOptions {
            interrupt_at: Some(Duration::from_secs(3)),
            ..Default::default()
        },
    );
    assert_eq!(out.stop, StopCause::Requested);
    assert!(!out.stop.is_fault());
    assert_eq!(out.rows.last().unwrap().phase, Phase::Stopped);
    assert!(first_quick_stop(&c, &out).is_some());
    let (_, last) = out.truth.last().unwrap();
    assert!(
        last.velocity[0].abs() < 1e-3,
        "cart still moving at {} m/s",
        last.velocity[0]
    );
}

#[test]
fn saturation_is_recovered_marked_and_never_exceeded_on_the_bus() {
    let u_max = 0.3;
    let c = config(|c| {
        c.scenario.steps.clear();
        c.controller.u_max = u_max;
        c.scenario.kicks = vec![rig::Kick {
            at_s: 2.0,
            delta_rad_s: 0.6,
        }];
    });
    let out = run(&c, SimOptions::default());
    assert_eq!(out.stop, StopCause::Requested, "the kick is recovered");
    let saturated = out.rows.iter().filter(|r| r.saturated).count();
    assert!(
        saturated as f64 * 0.01 >= 0.2,
        "only {saturated} saturated cycles"
    );
    for r in &out.rows {
        assert_eq!(
            r.saturated,
            (r.u.abs() - u_max).abs() < 1e-12,
            "row at {} s: u = {}",
            r.time_s,
            r.u
        );
    }
    let limit_um_s = u_max * c.plant.cart.servo_gain * 1e6;
    let commands = sim::commands(&c, &out.control_frames);
    assert!(commands.len() > 900);
    for (t, _, target) in commands {
        assert!(
            f64::from(target).abs() <= limit_um_s + 0.5,
            "command {target} µm/s at {t}"
        );
    }
}

/// `config/lossy-bus.toml`: 5 % of the frames lost, the tolerances raised to match. Every seed
/// balances — among them runs that lose three heartbeats in a row, and one (seed 7) that loses
/// the NMT start of an encoder, which the loop then starts again before it balances.
#[test]
fn five_percent_frame_loss_still_balances() {
    let text = include_str!("../../config/lossy-bus.toml");
    let lossy = rig::Config::from_toml_str(text).expect("config/lossy-bus.toml is valid");
    assert_eq!(lossy.scenario.bus_faults.drop_probability, 0.05);
    let mut late_cycles = 0;
    for seed in 0..8 {
        let mut c = lossy.clone();
        c.scenario.seed = seed;
        c.scenario.steps.clear();
        let out = run(&c, SimOptions::default());
        assert_eq!(out.stop, StopCause::Requested, "seed {seed}");
        // The shell times the reaction of the cycles computed on a frame, not of those
        // computed at the deadline without one.
        let reaction = out.reaction.as_ref().expect("cycles computed on frames");
        assert_eq!(
            reaction.total.cycles,
            out.cycles - out.late_cycles,
            "seed {seed}"
        );
        late_cycles += out.late_cycles;
        let late: Vec<_> = truth(&out)
            .into_iter()
            .filter(|(t, _, _)| *t > 1.0)
            .collect();
        let peak = max_abs(late.iter().map(|s| s.2)).to_degrees();
        assert!(peak < 2.0, "seed {seed}: {peak}°");
    }
    assert!(late_cycles > 0, "no seed lost an encoder frame");
}

#[test]
fn a_bus_off_is_a_safe_stop() {
    let c = config(|c| {
        c.scenario.steps.clear();
        c.scenario.bus_faults.bus_off = Some(rig::BusOff {
            at_s: 3.0,
            duration_s: 0.1,
        });
    });
    let out = run(&c, SimOptions::default());
    assert!(out.stop.is_fault(), "{:?}", out.stop);
}

#[test]
fn the_same_seed_gives_the_same_run() {
    let c = config(|c| {
        c.encoders.pendulum_noise_counts = 1.0;
        c.scenario.bus_faults.drop_probability = 0.01;
        c.controller.stale_cycles = 6;
        c.timing.rpdo_timeout_periods = 8;
        c.scenario.duration_s = 5.0;
    });
    let a = run(&c, SimOptions::default());
    let b = run(&c, SimOptions::default());
    assert_eq!(a.rows, b.rows);
    let frames = |o: &SimOutcome| {
        o.control_frames
            .iter()
            .map(|r| (r.timestamp, r.frame))
            .collect::<Vec<_>>()
    };
    assert_eq!(frames(&a), frames(&b));
    let other = run(
        &config(|x| {
            *x = {
                let mut y = c.clone();
                y.scenario.seed = 2;
                y
            }
        }),
        SimOptions::default(),
    );
    assert_ne!(frames(&a), frames(&other), "another seed gives another run");
}

#[test]
fn both_plants_swing_up_and_balance_within_10_s() {
    for kind in [rig::PlantKind::Cart, rig::PlantKind::Rotary] {
        let c = config(|c| {
            c.plant.kind = kind;
            c.controller.swing_up = true;
            c.scenario.initial_angle_deg = 180.0;
            c.scenario.steps.clear();
            c.scenario.duration_s = 15.0;
        });
        let out = run(&c, SimOptions::default());
        assert_eq!(out.stop, StopCause::Requested, "{kind:?}");
        let balanced_from = out
            .rows
            .iter()
            .find(|r| r.phase == Phase::Balancing)
            .map(|r| r.time_s)
            .unwrap_or_else(|| panic!("{kind:?} never balanced"));
        assert!(
            balanced_from < 10.0,
            "{kind:?} balanced only at {balanced_from} s"
        );
        assert!(
            out.rows
                .iter()
                .skip_while(|r| r.phase != Phase::Balancing)
                .all(|r| r.phase != Phase::SwingUp || r.time_s > 14.0)
        );
        let limit = match kind {
            rig::PlantKind::Cart => c.plant.cart.rail_limit_m,
            rig::PlantKind::Rotary => c.plant.rotary.arm_limit_rad,
        };
        let all: Vec<_> = out.truth.iter().map(|(_, s)| s.position[0]).collect();
        assert!(
            max_abs(all.into_iter()) < limit,
            "{kind:?} left its travel range"
        );
        assert!(out.rows.iter().all(|r| r.u.abs() <= 10.0 + 1e-9));
        let settled: Vec<_> = out
            .rows
            .iter()
            .filter(|r| r.time_s > balanced_from + 2.0 && r.phase == Phase::Balancing)
            .collect();
        assert!(settled.len() > 200);
        assert!(settled.iter().all(|r| {
            controller::control::swing_up::wrap_angle(r.estimate[out.plan.angle_index]).abs()
                < 2f64.to_radians()
        }));
    }
}

#[test]
fn a_dry_run_never_enables_the_drive_and_never_moves_it() {
    let c = config(|c| c.scenario.duration_s = 2.0);
    let out = run(
        &c,
        SimOptions {
            dry_run: true,
            ..Default::default()
        },
    );
    assert_eq!(out.stop, StopCause::Requested);
    assert!(
        out.rows.iter().any(|r| r.phase == Phase::Balancing),
        "the loop ran"
    );
    let commands = sim::commands(&c, &out.control_frames);
    assert!(commands.len() > 150);
    for (t, cw, target) in &commands {
        assert_ne!(cw & 0x000F, 0x000F, "enable operation sent at {t}");
        assert_eq!(*target, 0, "a target sent at {t}");
    }
    let moved = max_abs(out.truth.iter().map(|(_, s)| s.position[0]));
    assert!(moved < 1e-9, "the cart moved {moved} m");
}

/// A drive as a vendor ships it (controlword alone in RPDO1, target velocity in RPDO2, the
/// statusword alone in TPDO1 on change, the actuals in TPDO2 on a timer, no heartbeat): the
/// master commissions it at boot and the loop balances exactly as on a drive that already
/// spoke the catalogue.
#[test]
fn a_drive_with_its_vendors_factory_mapping_is_commissioned_and_balances() {
    let text = "[drive]\nfactory = \"vendor\"\n";
    let vendor = rig::Config::from_toml_str(text).unwrap();
    let out = run(&vendor, SimOptions::default());
    let catalogue = run(&rig::Config::default(), SimOptions::default());
    assert_eq!(out.rows, catalogue.rows, "the same telemetry, row for row");
    // The vendor drive's RPDO2 was disabled and its TPDOs remapped: no frame on 0x301 after
    // the boot, and the drive's TPDO1 carries 6 bytes again.
    let tpdo1 = vendor.catalogue.drive_tpdo1_cob_id().raw();
    let lengths: Vec<usize> = out
        .control_frames
        .iter()
        .filter(|r| r.frame.raw_id() == u32::from(tpdo1))
        .map(|r| r.frame.data().len())
        .collect();
    assert!(
        lengths.iter().rev().take(100).all(|&n| n == 6),
        "{lengths:?}"
    );
}

#[test]
fn mpc_balances_the_step_with_a_failure_every_third_cycle_on_the_lqr_fallback() {
    let c = config(|c| {
        c.controller.law = rig::Law::Mpc;
        c.controller.mpc.fail_every = 3;
    });
    let out = run(&c, SimOptions::default());
    assert_eq!(out.stop, StopCause::Requested, "{}", out.stop);
    let counts = controller::telemetry::MpcCounts::of(&out.rows).expect("an MPC run");
    // The controller's own count (its report, as `controller run` prints it) is the rows',
    // with the wall-clock time of each cycle that ran the law, timed once by the node's shell.
    let mut reported = out.mpc.clone().expect("the report's counts");
    let times = reported
        .compute
        .take()
        .expect("the shell timed the law's cycles");
    assert_eq!(reported, counts);
    assert_eq!(times.cycles, counts.cycles as u64, "{times:?}");
    assert!(
        times.p50_us <= times.p99_us && times.p99_us <= times.max_us,
        "{times:?}"
    );
    assert_eq!(times.budget_us, 5000);
    assert!(counts.cycles >= 990, "{counts:?}");
    assert_eq!(counts.failed, counts.cycles / 3, "{counts:?}");
    assert_eq!(counts.solved + counts.failed, counts.cycles, "{counts:?}");
    let peak_angle = max_abs(truth(&out).iter().map(|(_, _, a)| *a)).to_degrees();
    // The LQR alone leans 1.25° into document 000's step.
    assert!(peak_angle < 2.0, "peak |angle| {peak_angle}°");
    let settled = truth(&out).last().map_or(0.0, |(_, x, _)| *x);
    // The LQR alone ends 0.5 mm from the reference.
    assert!(
        (settled - 0.1).abs() < 0.002,
        "cart at {settled} m after the 0.1 m step"
    );
}
