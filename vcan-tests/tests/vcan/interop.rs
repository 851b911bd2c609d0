//! The rig as a user meets it with the project's own tools before the first run: `controller
//! probe --all` on the emulators.

use std::time::Duration;

use vcan_tests::process::run_ok;
use vcan_tests::rig::{DRIVE, Rig, RigSpec};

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
