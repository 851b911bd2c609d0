//! A standard CANopen tool (python-canopen) against the rig: as a second master of the
//! emulated drive, and as the vendor tool that left the nodes with another PDO layout.

use std::time::Duration;

use vcan_tests::canopen::{DriveCommand, DriveStatus, emcy_id};
use vcan_tests::env::{eds, python_script};
use vcan_tests::process::run_ok;
use vcan_tests::rig::{self, DRIVE, Rig, RigSpec};

/// The target velocity python-canopen sets, in the drive's units (µm/s): 50 mm/s.
const TARGET_UM_S: i32 = 50_000;

vcan_test!(
    python_canopen_enables_the_drive_in_profile_velocity_and_it_holds_the_target,
    |dir| {
        let mut rig = Rig::new(dir, RigSpec::default());
        rig.start_drive();
        std::thread::sleep(Duration::from_millis(500));
        let mut script = python_script("cia402_profile_velocity.py");
        script
            .args(["--iface", &rig.spec.control, "--node"])
            .arg(rig.spec.nodes.drive.to_string())
            .arg("--eds")
            .arg(eds("drive.eds"))
            .args(["--velocity", &TARGET_UM_S.to_string(), "--hold", "1.5"]);
        let out = run_ok(script, Duration::from_secs(60));
        eprintln!("python-canopen:\n{out}");
        rig.hold(Duration::from_millis(300), &[DRIVE]);
        let nodes = rig.spec.nodes;
        let recording = rig.stop();
        let log = &recording.control;

        assert_eq!(
            log.count(emcy_id(nodes.drive)),
            0,
            "the drive sent an emergency while python-canopen drove it"
        );
        // From the drive's TPDO1: enabled, then at the target within 2 % once the servo settled.
        let statuses: Vec<_> = log
            .with_id(nodes.drive_tpdo1())
            .filter_map(|r| DriveStatus::decode(r).map(|s| (r.time, s)))
            .collect();
        let enabled = statuses
            .iter()
            .find(|(_, s)| s.operation_enabled())
            .map(|(t, _)| *t)
            .expect("the drive never reported operation enabled");
        let disabled = statuses
            .iter()
            .find(|(t, s)| *t > enabled && !s.operation_enabled())
            .map(|(t, _)| *t)
            .expect("python-canopen never disabled the drive");
        let at_target: Vec<_> = statuses
            .iter()
            .filter(|(t, s)| {
                *t > enabled && *t < disabled && s.velocity_um_s.abs_diff(TARGET_UM_S) <= 1_000
            })
            .collect();
        let first = at_target
            .first()
            .map(|(t, _)| *t)
            .expect("velocity actual never reached the target");
        // Once there, it stays there until the drive is disabled.
        for (t, s) in statuses
            .iter()
            .filter(|(t, _)| *t >= first && *t < disabled)
        {
            assert!(
                s.velocity_um_s.abs_diff(TARGET_UM_S) <= 1_000,
                "velocity actual {} µm/s at {t:?} (target {TARGET_UM_S})",
                s.velocity_um_s
            );
        }
        assert!(
            disabled - first > Duration::from_millis(1000),
            "at the target for only {:?}",
            disabled - first
        );
        eprintln!(
            "enabled at {enabled:?}, at target {:?} later, held {:?}",
            first - enabled,
            disabled - first
        );
    }
);

vcan_test!(
    the_controller_restores_its_layout_after_a_vendor_tool_remapped_every_node,
    |dir| {
        let mut rig = Rig::new(dir, RigSpec::default());
        rig.start_drive();
        rig.start_encoders();
        std::thread::sleep(Duration::from_millis(500));
        let nodes = rig.spec.nodes;
        let mut remap = python_script("remap.py");
        remap
            .args(["--iface", &rig.spec.control, "--drive"])
            .arg(nodes.drive.to_string())
            .arg(eds("drive.eds"))
            .arg("--encoder")
            .arg(nodes.cart_encoder.to_string())
            .arg(eds("linear-encoder.eds"))
            .arg("--encoder")
            .arg(nodes.pendulum_encoder.to_string())
            .arg(eds("encoder.eds"));
        let out = run_ok(remap, Duration::from_secs(60));
        eprintln!("python-canopen:\n{out}");
        rig.start_controller();
        rig.wait_balancing();
        rig.hold(Duration::from_secs(5), &rig::ALL);
        let recording = rig.stop();
        let log = &recording.control;
        // Balancing with the catalogue's layout: 6-byte drive TPDO1 and RPDO1 frames again.
        let enabled = rig::enabled_at(log, &nodes).expect("operation enabled");
        let commands = log
            .with_id(nodes.drive_rpdo1())
            .filter(|r| r.time > enabled)
            .filter(|r| DriveCommand::decode(r).is_some())
            .count();
        assert!(commands > 400, "{commands} drive commands after enabling");
    }
);

vcan_test!(
    probe_finds_every_node_with_its_name_within_two_seconds,
    |dir| {
        let mut rig = Rig::new(dir, RigSpec::default());
        rig.start_drive();
        rig.start_encoders();
        std::thread::sleep(Duration::from_millis(500));
        let mut probe = vcan_tests::env::program("controller");
        probe.args(["probe", "--all", "--iface", &rig.spec.control]);
        let started = std::time::Instant::now();
        let out = run_ok(probe, Duration::from_secs(30));
        let wall = started.elapsed();
        eprintln!("controller probe --all ({wall:?}):\n{out}");
        rig.hold(Duration::from_millis(100), &[DRIVE]);
        let _ = rig.stop();
        for name in [
            "pendulum-can drive emulator",
            "pendulum-can linear encoder emulator",
            "pendulum-can rotary encoder emulator",
        ] {
            assert!(out.contains(name), "no `{name}` in the probe's output");
        }
        assert!(out.contains("3 node(s) found"), "{out}");
        assert!(
            wall <= Duration::from_secs(2),
            "probe --all took {wall:?} (goal ≤ 2 s)"
        );
    }
);
