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
        // The scan's own time, as the probe prints it: the process's start-up (a large binary
        // read through the VM's shared file system) is not the bus's.
        let scan_s: f64 = out
            .lines()
            .find_map(|l| {
                l.strip_prefix("probe: 3 node(s) found in ")
                    .and_then(|rest| rest.strip_suffix(" s"))
            })
            .and_then(|s| s.parse().ok())
            .unwrap_or_else(|| panic!("no `probe: 3 node(s) found in … s` line:\n{out}"));
        eprintln!("[probe] scan {scan_s:.3} s, whole process {wall:?}");
        assert!(scan_s <= 2.0, "the scan took {scan_s} s (goal ≤ 2 s)");
    }
);
