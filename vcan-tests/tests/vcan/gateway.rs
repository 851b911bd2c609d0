//! The controller on another host: in its own network namespace, reaching the control bus
//! through a vxcan pair and the kernel's CAN gateway. It boots the rig, balances, and the hop
//! the gateway adds is measured from candump on both sides of it.

use std::time::Duration;

use vcan_tests::candump::{Log, Record};
use vcan_tests::canopen::{NMT, SYNC};
use vcan_tests::capture::Candump;
use vcan_tests::gateway::Gateway;
use vcan_tests::rig::{self, ALL, Rig, RigSpec};

use crate::util::{assert_peak_angle, quantiles, truth_between};

const BALANCE: Duration = Duration::from_secs(10);
const ANGLE_LIMIT_DEG: f64 = 5.0;

/// For every frame on `from` the time until the same frame (identifier and data) appears on
/// `to`, within 50 ms; frames never seen there are counted apart.
fn hops(from: &[&Record], to: &Log) -> (Vec<f64>, usize) {
    let window = Duration::from_millis(50);
    let mut delays = Vec::new();
    let mut lost = 0;
    let mut start = 0;
    for frame in from {
        while start < to.records.len() && to.records[start].time + window < frame.time {
            start += 1;
        }
        let copy = to.records[start..]
            .iter()
            .take_while(|r| r.time <= frame.time + window)
            .find(|r| r.id == frame.id && r.data == frame.data && r.time >= frame.time);
        match copy {
            Some(copy) => delays.push((copy.time - frame.time).as_secs_f64() * 1e6),
            None => lost += 1,
        }
    }
    (delays, lost)
}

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
        drop(gateway);

        let states = truth_between(&recording.plant, enabled, stopped_at, 500);
        assert_peak_angle("gateway", &states, enabled, ANGLE_LIMIT_DEG);

        // The controller's frames come out of the pair (vxcan0) and go onto vcan0; the nodes'
        // frames go the other way.
        let from_controller = |r: &&Record| {
            let id = r.id as u16;
            id == SYNC
                || id == NMT
                || id == nodes.drive_rpdo1()
                || (0x600..0x680).contains(&id)
                || id == 0x77F
        };
        let outbound: Vec<&Record> = near.records.iter().filter(from_controller).collect();
        let inbound: Vec<&Record> = recording
            .control
            .records
            .iter()
            .filter(|r| r.iface == "vcan0" && !from_controller(r))
            .filter(|r| r.time >= enabled && r.time < stopped_at)
            .collect();
        let (mut out_us, out_lost) = hops(&outbound, &recording.control);
        let (mut in_us, in_lost) = hops(&inbound, &near);
        assert!(
            out_us.len() > 500,
            "{} controller frames crossed",
            out_us.len()
        );
        assert!(in_us.len() > 1000, "{} node frames crossed", in_us.len());
        for (what, delays, lost) in [
            ("controller → bus", &mut out_us, out_lost),
            ("bus → controller", &mut in_us, in_lost),
        ] {
            let n = delays.len();
            let (p50, p99, max) = quantiles(delays);
            eprintln!(
                "[gateway] hop {what}: p50 {p50:.0} µs, p99 {p99:.0} µs, max {max:.0} µs \
                 ({n} frames, {lost} not seen on the other side)"
            );
            assert_eq!(lost, 0, "{lost} frames {what} did not cross the gateway");
        }
    }
);
