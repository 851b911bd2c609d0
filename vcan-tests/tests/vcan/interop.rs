//! The rig as a user meets it with the project's own tools before the first run: `controller
//! probe --all` on the emulators, and `controller probe --plan` before and after the
//! commissioning of a drive that leaves the factory with its vendor's mapping.

use std::time::Duration;

use vcan_tests::process::run_ok;
use vcan_tests::rig::{DRIVE, ENCODERS, Rig, RigSpec};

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

// The vendor's drive (controlword alone in RPDO1, the target in RPDO2, statusword alone in
// TPDO1 on change, the actuals on a timer, no heartbeat) as the balance test commissions it.
vcan_test!(
    probe_plan_shows_the_remap_of_a_vendor_drive_and_nothing_once_commissioned,
    |dir| {
        let spec = RigSpec {
            config: Some("[drive]\nfactory = \"vendor\"\n".into()),
            ..RigSpec::default()
        };
        let mut rig = Rig::new(dir, spec);
        let config = dir.path().join("rig.toml");
        let nodes = rig.spec.nodes;
        rig.start_drive();
        rig.start_encoders();
        std::thread::sleep(Duration::from_millis(500));
        let probe = |rig: &Rig| {
            let mut probe = vcan_tests::env::program("controller");
            probe.args(["probe", "--plan", "--iface", &rig.spec.control]);
            probe.arg("--config").arg(&config);
            let out = run_ok(probe, Duration::from_secs(30));
            eprintln!("controller probe --plan:\n{out}");
            out
        };
        let before = probe(&rig);
        let drive = pending_writes(&before, nodes.drive);
        for object in ["0x1600:", "0x1A00:", "0x1017:00"] {
            assert!(
                drive.iter().any(|w| w.starts_with(object)),
                "no write to {object} in the drive's plan: {drive:?}"
            );
        }

        let mut run = vcan_tests::env::program("controller");
        run.args([
            "run",
            "--dry-run",
            "--duration",
            "1",
            "--iface",
            &rig.spec.control,
        ]);
        run.arg("--config").arg(&config);
        run_ok(run, Duration::from_secs(60));

        let after = probe(&rig);
        rig.hold(Duration::from_millis(100), &[DRIVE, ENCODERS]);
        let _ = rig.stop();
        let drive = pending_writes(&after, nodes.drive);
        assert!(
            drive.is_empty(),
            "the commissioned drive still needs {drive:?}"
        );
        // The encoders' preset value is a command: written at every boot, whatever they hold.
        let preset = format!("0x{:04X}:00", protocol::od::PRESET_VALUE.0);
        for node in [nodes.cart_encoder, nodes.pendulum_encoder] {
            let writes = pending_writes(&after, node);
            assert!(
                writes.iter().all(|w| w.starts_with(&preset)),
                "node {node} still needs {writes:?}"
            );
        }
    }
);

/// The writes `controller probe --plan` printed for `node` (`0x1600:01 ← 0x60400010`), empty
/// when it holds its plan.
///
/// # Panics
/// The output has no plan of `node`, or says the plan cannot be applied.
fn pending_writes(out: &str, node: u8) -> Vec<String> {
    let heading = format!("plan of node {node}:");
    let section: Vec<&str> = out
        .lines()
        .skip_while(|l| *l != heading)
        .skip(1)
        .take_while(|l| l.starts_with("  "))
        .collect();
    assert!(!section.is_empty(), "no `{heading}` in the probe's output");
    assert!(
        !section.iter().any(|l| l.contains("cannot be applied")),
        "node {node}: {section:?}"
    );
    if section.iter().any(|l| l.contains("nothing to write")) {
        return Vec::new();
    }
    section
        .iter()
        .skip_while(|l| !l.contains("to bring it there:"))
        .skip(1)
        .map(|l| l.trim().to_owned())
        .collect()
}
