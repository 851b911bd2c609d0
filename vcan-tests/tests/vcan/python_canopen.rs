//! A standard CANopen tool (python-canopen) against the rig: as a second master of the
//! emulated drive, and as the vendor tool that left the nodes with another PDO layout.
//!
//! In the software-emulated VM the interpreter needs tens of seconds just to import
//! python-canopen (hundreds of modules read through the VM's shared filesystem), so the scripts
//! get minutes, and they print when they are ready.

use std::time::{Duration, Instant};

use vcan_tests::candump::Log;
use vcan_tests::canopen::{DriveCommand, DriveStatus, emcy_id};
use vcan_tests::env::{eds, python_script};
use vcan_tests::process::{Proc, run_ok};
use vcan_tests::rig::{self, DRIVE, Rig, RigSpec};

/// The target velocity python-canopen sets, in the drive's units (µm/s): 50 mm/s.
const TARGET_UM_S: i32 = 50_000;

/// How long a script may take, imports included.
const SCRIPT_TIMEOUT: Duration = Duration::from_secs(300);

/// SDO download requests from a client to `node` for an object of `index`, sent in `during`.
fn sdo_downloads(log: &Log, node: u8, index: u16, during: std::ops::Range<Duration>) -> usize {
    let [lo, hi] = index.to_le_bytes();
    log.with_id(0x600 + u16::from(node))
        .filter(|r| during.contains(&r.time))
        .filter(|r| r.data.len() == 8 && r.data[0] & 0xE0 == 0x20 && r.data[1..3] == [lo, hi])
        .count()
}

/// Everything a log can hold.
const ALL_TIME: std::ops::Range<Duration> = Duration::ZERO..Duration::MAX;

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
            .args(["--velocity", &TARGET_UM_S.to_string(), "--hold", "1.5"])
            // The drive's TPDOs are synchronous: every SYNC brings two frames that the
            // interpreter decodes, which a software-emulated VM cannot keep up with at 100 Hz.
            .args(["--sync-period", "0.05"]);
        let out = run_ok(script, SCRIPT_TIMEOUT);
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
        assert!(
            sdo_downloads(log, nodes.drive, 0x60FF, ALL_TIME) >= 1,
            "python-canopen never wrote the target velocity 0x60FF by SDO"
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
        let first = statuses
            .iter()
            .find(|(t, s)| {
                *t > enabled && *t < disabled && s.velocity_um_s.abs_diff(TARGET_UM_S) <= 1_000
            })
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
            "enabled at {enabled:?}, at the target {:?} later, held {:?} until disabled",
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
        let out = run_ok(remap, SCRIPT_TIMEOUT);
        eprintln!("python-canopen:\n{out}");
        for node in [nodes.drive, nodes.cart_encoder, nodes.pendulum_encoder] {
            assert!(
                out.contains(&format!(" {node}: remapped")),
                "python-canopen did not remap node {node}:\n{out}"
            );
        }
        // candump stamps frames with the realtime clock: what comes after this is the
        // controller's.
        let booted = rig::wall_now();
        rig.start_controller();
        rig.wait_balancing();
        rig.hold(Duration::from_secs(5), &rig::ALL);
        let recording = rig.stop();
        let log = &recording.control;
        // A node the controller reset would be back at its power-on parameters with nothing
        // left to write: the controller reads every heartbeat that waited through a stalled
        // start before its boot timers act.
        let resets: Vec<_> = log
            .with_id(0x000)
            .filter(|r| r.time >= booted && r.data.first() == Some(&0x82))
            .map(|r| r.data.clone())
            .collect();
        assert!(resets.is_empty(), "the controller reset nodes: {resets:?}");
        // The vendor tool changed what the catalogue needs, and the controller wrote it back.
        for (node, object) in [
            (nodes.drive, 0x1600),
            (nodes.drive, 0x1A00),
            (nodes.cart_encoder, 0x1800),
            (nodes.pendulum_encoder, 0x1800),
        ] {
            let by_tool = sdo_downloads(log, node, object, Duration::ZERO..booted);
            let by_controller = sdo_downloads(log, node, object, booted..Duration::MAX);
            eprintln!(
                "node {node}, 0x{object:04X}: {by_tool} SDO writes by the tool, {by_controller} by the controller"
            );
            assert!(
                by_tool > 0,
                "the tool never wrote 0x{object:04X} of node {node}"
            );
            assert!(
                by_controller > 0,
                "the controller did not write 0x{object:04X} of node {node} back"
            );
        }
        // The layout on the bus is the catalogue's once the loop runs. The
        // drive's TPDO1 carries statusword and velocity actual (6 bytes, not the tool's 2), and
        // each encoder answers every SYNC (not the tool's 50 ms timer).
        let enabled = rig::enabled_at(log, &nodes).expect("operation enabled");
        let after = |id: u16| log.with_id(id).filter(move |r| r.time > enabled);
        assert!(
            after(nodes.drive_tpdo1()).all(|r| r.data.len() == 6),
            "a drive TPDO1 after enabling is not the catalogue's 6 bytes"
        );
        let syncs = after(vcan_tests::canopen::SYNC).count();
        for id in nodes.encoder_tpdos() {
            let frames = after(id).count();
            assert!(
                frames * 10 >= syncs * 9,
                "encoder TPDO 0x{id:03X}: {frames} frames for {syncs} SYNCs after enabling"
            );
        }
        // Balancing with the catalogue's layout: the drive's RPDO1 frames decode as its command.
        let commands = log
            .with_id(nodes.drive_rpdo1())
            .filter(|r| r.time > enabled)
            .filter(|r| DriveCommand::decode(r).is_some())
            .count();
        assert!(
            syncs as f64 > 0.5 * 5.0 / recording.timing().ts.as_secs_f64()
                && commands * 10 >= syncs * 9,
            "{commands} drive commands for {syncs} SYNCs after enabling"
        );
        eprintln!("{commands} drive commands in the catalogue's layout after enabling");
    }
);

/// The node ID the python-canopen slave takes: one the rig does not use.
const PYTHON_NODE: u8 = 9;

vcan_test!(
    probe_reads_the_long_strings_of_a_python_canopen_slave_with_segmented_transfers,
    |dir| {
        let mut rig = Rig::new(dir, RigSpec::default());
        rig.start_drive();
        rig.start_encoders();
        let name = "python-canopen LocalNode standing in for a rotary encoder";
        let mut slave = python_script("slave.py");
        slave
            .args(["--iface", &rig.spec.control, "--node"])
            .arg(PYTHON_NODE.to_string())
            .arg("--eds")
            .arg(eds("encoder.eds"))
            .args(["--name", name]);
        let mut slave = Proc::spawn("python-canopen-slave", slave, dir.path());
        let ready = Instant::now() + SCRIPT_TIMEOUT;
        while !slave.stdout_text().contains("ready") {
            slave.assert_running("before it was ready");
            assert!(
                Instant::now() < ready,
                "the python-canopen slave was not ready in time"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
        let mut probe = vcan_tests::env::program("controller");
        // The interpreter in a software-emulated VM can take longer than the default 100 ms
        // to answer: a slow node is what --timeout-ms is for.
        probe.args([
            "probe",
            "--all",
            "--timeout-ms",
            "1000",
            "--iface",
            &rig.spec.control,
        ]);
        let out = run_ok(probe, Duration::from_secs(120));
        eprintln!("controller probe --all:\n{out}");
        slave.assert_running("after the probe");
        slave.signal(libc::SIGTERM);
        rig.hold(Duration::from_millis(100), &[DRIVE]);
        let _ = rig.stop();
        let line = out
            .lines()
            .find(|l| {
                l.trim_start()
                    .starts_with(&format!("node {PYTHON_NODE:3}:"))
            })
            .unwrap_or_else(|| panic!("probe did not find node {PYTHON_NODE}:\n{out}"));
        assert!(line.contains(name), "no device name `{name}` in `{line}`");
        assert!(
            out.contains("hardware python-canopen hardware")
                && out.contains("software python-canopen software"),
            "the versions were not read:\n{out}"
        );
        assert!(out.contains("4 node(s) found"), "{out}");
    }
);
