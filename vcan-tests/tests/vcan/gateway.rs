//! The controller on another host: in its own network namespace, reaching the control bus
//! through a vxcan pair and the kernel's CAN gateway. It boots the rig, balances, and the hop
//! the gateway adds is reported by `controller timing --hop` from candump on both sides of it.

use std::time::Duration;

use vcan_tests::candump::Record;
use vcan_tests::capture::Candump;
use vcan_tests::env::program;
use vcan_tests::gateway::Gateway;
use vcan_tests::process::run_ok;
use vcan_tests::rig::{self, ALL, CONTROLLER, Rig, RigSpec};

use crate::util::{assert_peak_angle, secs, truth_between};

const BALANCE: Duration = Duration::from_secs(10);
/// The pendulum stays up through the hop: within ±10°, a third of the safe stop's 30°. (The
/// balance tests judge a step response to ±5°; here a guest stall on a slow host swung it to
/// 6.3°, from which it recovered.)
const ANGLE_LIMIT_DEG: f64 = 10.0;

vcan_test!(
    a_controller_behind_the_can_gateway_boots_and_balances,
    |dir| {
        let gateway = Gateway::new("vcan0", "pcan-controller", "vxcan0", "vxcan1");
        let mut rig = Rig::new(dir, RigSpec::default());
        let near = Candump::start(dir.path(), &gateway.near);
        rig.start_drive();
        rig.start_encoders();
        rig.start_controller_through(&gateway);
        let nodes = rig.spec.nodes;
        let log = rig.wait_balancing();
        let enabled = rig::enabled_at(&log, &nodes).expect("operation enabled");
        rig.hold((enabled + BALANCE).saturating_sub(rig::wall_now()), &ALL);
        let stopped_at = rig::wall_now();
        eprintln!("[gateway] rules at the end:\n{}", gateway.rules());
        let recording = rig.stop();
        let near = near.stop();
        let bus = gateway.bus.clone();
        let sides = format!("{bus},{}", gateway.near);
        drop(gateway);

        let states = truth_between(&recording, enabled, stopped_at);
        let cycles = secs(enabled, stopped_at) / recording.timing().ts.as_secs_f64();
        assert_peak_angle("gateway", &states, enabled, ANGLE_LIMIT_DEG);

        // One log per side over the balancing run, as a candump on each side writes them;
        // `controller timing --hop` reads the two merged by time and pairs each frame with its
        // forwarded copy.
        let window = |r: &&Record| r.time >= enabled && r.time < stopped_at;
        let write = |name: &str, records: &[Record]| {
            let path = dir.path().join(name);
            let text: String = records
                .iter()
                .filter(window)
                .map(|r| format!("{r}\n"))
                .collect();
            std::fs::write(&path, text).expect("write a side's log");
            path
        };
        let near_log = write("near-side.log", &near.records);
        let bus_log = write("bus-side.log", &recording.control.records);
        let mut timing = program(CONTROLLER);
        timing
            .arg("timing")
            .arg(&near_log)
            .arg(&bus_log)
            .args(["--hop", &sides, "--json"]);
        let report: serde_json::Value =
            serde_json::from_str(&run_ok(timing, Duration::from_secs(60))).expect("hop JSON");
        let directions = report["directions"].as_array().expect("directions");
        assert_eq!(directions.len(), 2, "{report}");
        for d in directions {
            let count = |k: &str| d[k].as_u64().unwrap_or(0);
            let us = |k: &str| d[k].as_f64().unwrap_or(f64::NAN);
            eprintln!(
                "[gateway] hop {} → {}: p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs ({} frames, {} not \
                 seen on the other side)",
                d["from"].as_str().unwrap_or("?"),
                d["to"].as_str().unwrap_or("?"),
                us("p50_us"),
                us("p99_us"),
                us("max_us"),
                count("forwarded"),
                count("not_forwarded"),
            );
            // Controller → bus carries SYNC and the command every cycle (and its heartbeat);
            // bus → controller both encoders' and the drive's TPDOs (and three heartbeats):
            // at least half of that.
            let per_cycle = if d["from"].as_str() == Some(bus.as_str()) {
                3.0
            } else {
                2.0
            };
            let least = (0.5 * per_cycle * cycles) as u64;
            assert!(count("forwarded") > least, "{d}");
            // Only a frame whose copy fell on the other side of the window's edges may lack it.
            assert!(
                count("not_forwarded") <= 4,
                "frames did not cross the gateway: {d}"
            );
        }
    }
);
