//! Faults, each proven from the candump logs, not just from process output.

use std::time::Duration;

use vcan_tests::candump::Log;
use vcan_tests::canopen::{
    DriveCommand, DriveStatus, Nodes, SYNC, emcy, emcy_code, emcy_id, heartbeat_id,
    heartbeat_state, nmt_state, truth,
};
use vcan_tests::configs;
use vcan_tests::rig::{self, ALL, CONTROLLER, DRIVE, ENCODERS, Rig, RigSpec};

use crate::util::{around, assert_exit, secs, states_published, tail};

/// What the VM's loose scheduling may add to a deadline measured on kernel timestamps.
const VM_SLACK: Duration = Duration::from_millis(100);

/// The first command of the safe stop after `after`: target 0 from there on to the end of the
/// log. Returns that command's time and whether a stop controlword (quick stop, disable)
/// followed.
fn safe_stop_after(log: &Log, nodes: &Nodes, after: Duration) -> Option<(Duration, bool)> {
    let commands: Vec<_> = log
        .with_id(nodes.drive_rpdo1())
        .filter(|r| r.time > after)
        .map(|r| (r.time, DriveCommand::decode(r)))
        .collect();
    let last_moving = commands
        .iter()
        .rposition(|(_, c)| c.is_none_or(|c| c.target_um_s != 0));
    let first_stop = last_moving.map_or(0, |i| i + 1);
    let (time, _) = commands.get(first_stop)?;
    let quick_stop = commands[first_stop..]
        .iter()
        .any(|(_, c)| c.is_some_and(|c| c.is_stop()));
    Some((*time, quick_stop))
}

vcan_test!(
    killing_the_controller_stops_the_drive_within_the_rpdo_timeout,
    |dir| {
        // The cart must be moving when the controller dies, or stopping proves nothing: kill it
        // during the step response.
        let spec = RigSpec {
            config: Some(configs::steps(&[(0.1, 3.0)])),
            ..RigSpec::default()
        };
        let mut rig = Rig::start(dir, spec);
        let nodes = rig.spec.nodes;
        let log = rig.wait_balancing();
        // The reference's clock starts when the drive is enabled.
        let t0 = rig::enabled_at(&log, &nodes).expect("operation enabled");
        let kill_at = t0 + Duration::from_millis(3300);
        rig.hold(kill_at.saturating_sub(rig::wall_now()), &ALL);
        rig.kill9(CONTROLLER);
        rig.hold(Duration::from_secs(2), &[DRIVE, ENCODERS]);
        let recording = rig.stop();
        let timing = recording.timing();
        let ts = timing.ts;
        let control = &recording.control;

        let last_command = control
            .with_id(nodes.drive_rpdo1())
            .last()
            .expect("a command")
            .time;
        let deadline = last_command + timing.rpdo_timeout + 2 * ts;
        let states = truth(&recording.plant);
        let at_kill = states
            .iter()
            .rev()
            .find(|t| t.time <= last_command)
            .expect("plant state before the kill");
        eprintln!(
            "[faults] cart at {:.1} mm/s when the last command was sent",
            at_kill.cart_velocity_m_s() * 1e3
        );
        assert!(
            at_kill.cart_velocity_m_s().abs() > 0.005,
            "the cart was not moving ({:.2} mm/s) when the controller died: the test proves nothing",
            at_kill.cart_velocity_m_s() * 1e3
        );

        // The drive notices: an EMCY (RPDO timeout, or the lost controller heartbeat).
        let emergency = control
            .with_id(emcy_id(nodes.drive))
            .find(|r| r.time > last_command)
            .unwrap_or_else(|| panic!("no EMCY from the drive after the controller died"));
        let code = emcy_code(emergency);
        assert!(
            matches!(code, Some(emcy::RPDO_TIMEOUT | emcy::HEARTBEAT)),
            "drive EMCY {emergency}: expected 0x8250 (RPDO timeout) or 0x8130 (heartbeat)"
        );
        assert!(
            emergency.time <= deadline + VM_SLACK,
            "drive EMCY {:.0} ms after the last command (bound {:.0} ms)",
            secs(last_command, emergency.time) * 1e3,
            secs(last_command, deadline) * 1e3
        );

        // From the deadline on, the drive applies no velocity command, and the cart comes to rest
        // (the servo's own lag, T = 10 ms, is the only motion left).
        let after: Vec<_> = states
            .iter()
            .filter(|t| t.time >= deadline + VM_SLACK)
            .collect();
        assert!(!after.is_empty(), "no plant state after the deadline");
        if let Some(bad) = after.iter().find(|t| t.state.command.abs() > 1e-6) {
            panic!(
                "the drive still applies command {} at {:.0} ms after the last command",
                bad.state.command,
                secs(last_command, bad.time) * 1e3
            );
        }
        let rest = after
            .iter()
            .find(|t| t.time >= deadline + VM_SLACK + 10 * ts)
            .expect("plant state 100 ms after the deadline");
        assert!(
            rest.cart_velocity_m_s().abs() < 0.001,
            "cart still at {:.2} mm/s {:.0} ms after the last command",
            rest.cart_velocity_m_s() * 1e3,
            secs(last_command, rest.time) * 1e3
        );
        // Any drive TPDO after the deadline reports velocity actual 0.
        for record in control
            .with_id(nodes.drive_tpdo1())
            .filter(|r| r.time > deadline + VM_SLACK + 10 * ts)
        {
            let status = DriveStatus::decode(record).expect("a TPDO1");
            assert!(
                status.velocity_um_s.abs() < 1000,
                "velocity actual in {record}"
            );
        }

        assert_exit(&recording, DRIVE, 0);
        assert_exit(&recording, ENCODERS, 0);
    }
);

vcan_test!(
    killing_the_encoder_emulator_safe_stops_the_controller_once_its_data_is_stale,
    |dir| {
        let mut rig = Rig::start(dir, RigSpec::default());
        let nodes = rig.spec.nodes;
        rig.wait_balancing();
        rig.hold(Duration::from_secs(2), &ALL);
        rig.kill9(ENCODERS);
        rig.hold(Duration::from_secs(1), &[DRIVE]);
        let controller_alive = rig.is_running(CONTROLLER);
        let recording = rig.stop();
        let timing = recording.timing();
        let ts = timing.ts;
        let control = &recording.control;

        let last_encoder = nodes
            .encoder_tpdos()
            .iter()
            .filter_map(|&id| control.with_id(id).last())
            .map(|r| r.time)
            .max()
            .expect("encoder TPDOs");
        // Stale for more than `stale_cycles` cycles (2 by default): the command of the cycle after
        // those is already the safe stop's.
        let syncs: Vec<_> = control
            .with_id(SYNC)
            .filter(|r| r.time > last_encoder)
            .map(|r| r.time)
            .collect();
        let (stop, quick_stop) = safe_stop_after(control, &nodes, last_encoder - 20 * ts)
            .unwrap_or_else(|| {
                panic!(
                    "no safe stop (target 0 to the end) after the encoders died\n{}",
                    around(control, last_encoder, 5 * ts)
                )
            });
        let stale = recording.config.controller.stale_cycles;
        let bound = syncs
            .get(stale as usize)
            .map_or(last_encoder + (stale + 1) * ts, |&sync| sync + ts);
        eprintln!(
            "[faults] safe stop {:.1} ms after the last encoder frame ({} SYNCs after it)",
            secs(last_encoder, stop) * 1e3,
            syncs.len()
        );
        assert!(
            stop > last_encoder,
            "the controller was stopping {:.1} ms before the encoders died: not their doing\n{}",
            secs(stop, last_encoder) * 1e3,
            tail(&recording.outputs[CONTROLLER], 10)
        );
        let reason = recording.outputs[CONTROLLER].to_ascii_lowercase();
        assert!(
            reason.contains("encoder"),
            "the controller's stop reason does not name the encoder:\n{}",
            tail(&reason, 10)
        );
        assert!(
            stop <= bound + VM_SLACK,
            "safe stop {:.1} ms after the last encoder frame, later than {} periods\n{}",
            secs(last_encoder, stop) * 1e3,
            stale + 1,
            around(control, last_encoder, 6 * ts)
        );
        let drive_left_enabled = control
            .with_id(nodes.drive_tpdo1())
            .filter(|r| r.time > stop)
            .filter_map(DriveStatus::decode)
            .any(|s| !s.operation_enabled());
        assert!(
            quick_stop || drive_left_enabled,
            "after target 0 the controller neither quick-stopped nor disabled the drive"
        );
        // A fault stop: the controller either waits in safe stop or exits 1; never a crash.
        if !controller_alive {
            assert_exit(&recording, CONTROLLER, 1);
        } else {
            let code = recording.exit(CONTROLLER).and_then(|s| s.code());
            assert!(
                matches!(code, Some(0 | 1)),
                "controller ended with {code:?}"
            );
        }
        assert_exit(&recording, DRIVE, 0);
    }
);

vcan_test!(
    killing_the_drive_emulator_makes_the_controller_exit_1_on_the_lost_heartbeat,
    |dir| {
        let mut rig = Rig::start(dir, RigSpec::default());
        let nodes = rig.spec.nodes;
        rig.wait_balancing();
        rig.hold(Duration::from_secs(2), &ALL);
        rig.kill9(DRIVE);
        let status = rig.wait_exit(CONTROLLER, Duration::from_secs(10));
        let recording = rig.stop();
        let timing = recording.timing();
        let ts = timing.ts;
        let control = &recording.control;
        let output = &recording.outputs[CONTROLLER];

        assert_eq!(
            status.code(),
            Some(1),
            "controller should exit 1 on the lost drive, got {status}\n{}",
            tail(output, 30)
        );
        assert!(
            output.to_ascii_lowercase().contains("heartbeat"),
            "the controller's reason does not mention the heartbeat:\n{}",
            tail(output, 30)
        );
        let last_beat = control
            .with_id(heartbeat_id(nodes.drive))
            .last()
            .expect("drive heartbeats")
            .time;
        let last_sync = control.with_id(SYNC).last().expect("SYNCs").time;
        eprintln!(
            "[faults] controller's last SYNC {:.0} ms after the drive's last heartbeat",
            secs(last_beat, last_sync) * 1e3
        );
        assert!(
            last_sync <= last_beat + timing.heartbeat_timeout + 3 * ts + VM_SLACK,
            "controller still cycling {:.0} ms after the drive's last heartbeat (consumer time \
         {:?})",
            secs(last_beat, last_sync) * 1e3,
            timing.heartbeat_timeout
        );
        assert_exit(&recording, ENCODERS, 0);
    }
);

/// A balancing rig whose drive emulator is killed and started again (a power blip), within a
/// heartbeat consumer time long enough for the restart; `re_enable` as given. Returns the rig
/// and the time of the restart.
fn reboot_the_drive(dir: &vcan_tests::TestDir, re_enable: bool) -> (Rig, Duration) {
    let spec = RigSpec {
        config: Some(configs::steps(&[]) + &configs::tolerant_heartbeat(5000, re_enable)),
        ..RigSpec::default()
    };
    let mut rig = Rig::start(dir, spec);
    rig.wait_balancing();
    rig.hold(Duration::from_secs(1), &ALL);
    rig.kill9(DRIVE);
    let restarted_at = rig::wall_now();
    rig.start_drive();
    (rig, restarted_at)
}

vcan_test!(
    a_restarted_drive_emulator_boots_again_and_the_controller_reports_it,
    |dir| {
        // A drive that reboots (a power blip) comes back within the heartbeat consumer time,
        // which this configuration makes long enough for a process restart. The controller
        // must notice the reboot, say so, and not re-enable the drive (re_enable = false).
        let (mut rig, restarted_at) = reboot_the_drive(dir, false);
        let nodes = rig.spec.nodes;
        let drive = nodes.drive;
        rig.wait_for(
            Duration::from_secs(15),
            "boot-up of the restarted drive",
            |log| {
                log.with_id(heartbeat_id(drive)).any(|r| {
                    r.time > restarted_at && heartbeat_state(r) == Some(nmt_state::BOOT_UP)
                })
            },
        );
        let status = rig.wait_exit(CONTROLLER, Duration::from_secs(10));
        rig.hold(Duration::from_secs(1), &[DRIVE, ENCODERS]);
        let recording = rig.stop();
        let timing = recording.timing();
        let ts = timing.ts;
        let control = &recording.control;
        let output = recording.outputs[CONTROLLER].to_ascii_lowercase();

        let report = output
            .lines()
            .find(|l| l.contains("boot") && l.contains(&drive.to_string()))
            .unwrap_or_else(|| {
                panic!(
                    "the controller did not report node {drive}'s reboot:\n{}",
                    tail(&output, 20)
                )
            });
        eprintln!("[faults] controller: {report}");
        assert_eq!(
            status.code(),
            Some(1),
            "a rebooted drive is a fault stop (exit 1), got {status}\n{}",
            tail(&output, 20)
        );
        // Not re-enabled: once the controller has seen the boot-up (give it a cycle), no
        // moving command and no operation enabled.
        let booted = control
            .with_id(heartbeat_id(drive))
            .find(|r| r.time > restarted_at && heartbeat_state(r) == Some(nmt_state::BOOT_UP))
            .expect("the boot-up")
            .time;
        for record in control
            .with_id(nodes.drive_rpdo1())
            .filter(|r| r.time > booted + 2 * ts)
        {
            let command = DriveCommand::decode(record).expect("a command");
            assert!(
                command.target_um_s == 0 && !command.enables(),
                "command {record} to the rebooted drive although re_enable = false"
            );
        }
        let reenabled = control
            .with_id(nodes.drive_tpdo1())
            .filter(|r| r.time > booted)
            .filter_map(DriveStatus::decode)
            .any(|s| s.operation_enabled());
        assert!(
            !reenabled,
            "the drive was re-enabled although re_enable = false"
        );
        assert_exit(&recording, DRIVE, 0);
        assert_exit(&recording, ENCODERS, 0);
    }
);

vcan_test!(
    a_restarted_drive_emulator_is_enabled_again_where_the_config_says_so,
    |dir| {
        // As above, with re_enable = true: the controller configures the rebooted drive again,
        // enables it, and balances on (the fresh emulator's pendulum starts upright).
        let (mut rig, restarted_at) = reboot_the_drive(dir, true);
        let nodes = rig.spec.nodes;
        let drive = nodes.drive;
        let status_id = nodes.drive_tpdo1();
        let log = rig.wait_for(
            Duration::from_secs(20),
            "the restarted drive in operation enabled again",
            |log| {
                let Some(booted) = log.with_id(heartbeat_id(drive)).find(|r| {
                    r.time > restarted_at && heartbeat_state(r) == Some(nmt_state::BOOT_UP)
                }) else {
                    return false;
                };
                log.with_id(status_id)
                    .filter(|r| r.time > booted.time)
                    .any(|r| DriveStatus::decode(r).is_some_and(|s| s.operation_enabled()))
            },
        );
        let enabled_again = log
            .with_id(status_id)
            .filter(|r| r.time > restarted_at)
            .find(|r| DriveStatus::decode(r).is_some_and(|s| s.operation_enabled()))
            .expect("enabled again")
            .time;
        rig.hold(Duration::from_secs(3), &ALL);
        let recording = rig.stop();
        let output = recording.outputs[CONTROLLER].to_ascii_lowercase();
        eprintln!(
            "[faults] drive enabled again {:.2} s after the restart",
            secs(restarted_at, enabled_again)
        );
        assert!(
            output.contains("enabling it again"),
            "the controller did not report re-enabling the drive:\n{}",
            tail(&output, 20)
        );
        // Balancing after the re-enable: the new drive's pendulum stays up.
        let since = enabled_again + Duration::from_millis(500);
        let states: Vec<_> = truth(&recording.plant)
            .into_iter()
            .filter(|t| t.time > since)
            .collect();
        let span = states
            .last()
            .map_or(Duration::ZERO, |t| t.time.saturating_sub(since));
        assert!(
            span > Duration::from_secs(2)
                && states.len() as f64 >= 0.5 * states_published(&recording, span),
            "only {} plant states over {:.2} s after the re-enable",
            states.len(),
            span.as_secs_f64()
        );
        let worst = states
            .iter()
            .map(|t| t.angle_deg().abs())
            .fold(0.0, f64::max);
        eprintln!("[faults] peak |angle| after the re-enable {worst:.2}°");
        assert!(worst < 5.0, "pendulum at {worst:.1}° after the re-enable");
        for name in ALL {
            assert_exit(&recording, name, 0);
        }
    }
);
