//! Boot on the live bus: the controller brings both emulators to operational and the drive to
//! operation enabled, as the control-bus log shows.

use std::time::Duration;

use vcan_tests::canopen::{
    DriveCommand, DriveStatus, NMT, PLANT_STATE, SYNC, heartbeat_id, heartbeat_state, nmt_state,
};
use vcan_tests::rig::{self, ALL, Rig, RigSpec};

use crate::util::{around, assert_exit};

/// Node ID of the controller (NMT master) in the default catalogue.
const MASTER: u8 = 127;

vcan_test!(
    controller_brings_the_emulators_to_operational_and_enables_the_drive,
    |dir| {
        let mut rig = Rig::start(dir, RigSpec::default());
        let nodes = rig.spec.nodes;
        rig.wait_balancing();
        rig.hold(Duration::from_secs(2), &ALL);
        let recording = rig.stop();
        let log = &recording.control;

        // NMT start, addressed to each node or to all of them.
        let starts: Vec<_> = log
            .with_id(NMT)
            .filter(|r| r.data.first() == Some(&0x01))
            .collect();
        assert!(
            !starts.is_empty(),
            "no NMT start command (000#01..) in the log"
        );
        for node in nodes.all() {
            let start = starts
                .iter()
                .find(|r| matches!(r.data.get(1), Some(&n) if n == node || n == 0))
                .unwrap_or_else(|| panic!("no NMT start for node {node}: {starts:?}"));
            let id = heartbeat_id(node);
            let boot = log
                .with_id(id)
                .find(|r| heartbeat_state(r) == Some(nmt_state::BOOT_UP))
                .unwrap_or_else(|| panic!("no boot-up frame {id:03X}#00 of node {node}"));
            assert!(
                boot.time < start.time,
                "node {node} booted after its NMT start"
            );
            let operational = log
                .with_id(id)
                .find(|r| heartbeat_state(r) == Some(nmt_state::OPERATIONAL))
                .unwrap_or_else(|| panic!("node {node} never reported operational ({id:03X}#05)"));
            assert!(operational.time > start.time);
            // Heartbeats keep coming at the producer period (100 ms): never a gap the
            // consumers would take for a lost node (the heartbeat consumer time).
            let consumer = recording.timing().heartbeat_timeout;
            let beats: Vec<_> = log
                .with_id(id)
                .filter(|r| r.time > operational.time)
                .collect();
            for pair in beats.windows(2) {
                let gap = pair[1].time - pair[0].time;
                assert!(
                    gap < consumer,
                    "node {node}: {gap:?} between heartbeats\n{}",
                    around(log, pair[0].time, Duration::from_millis(300))
                );
            }
        }
        assert!(
            log.count(heartbeat_id(MASTER)) > 0,
            "the controller produces no heartbeat ({:03X})",
            heartbeat_id(MASTER)
        );

        // The CiA 402 enable sequence: target 0 until the drive is enabled, then operation enabled.
        let enabled = rig::enabled_at(log, &nodes).expect("operation enabled");
        for command in log
            .with_id(nodes.drive_rpdo1())
            .filter(|r| r.time < enabled)
        {
            let decoded = DriveCommand::decode(command)
                .unwrap_or_else(|| panic!("malformed command before enabling: {command}"));
            assert_eq!(
                decoded.target_um_s, 0,
                "non-zero target before enabling: {command}"
            );
        }
        let states: Vec<u16> = log
            .with_id(nodes.drive_tpdo1())
            .filter_map(DriveStatus::decode)
            .map(|s| s.statusword & 0x6F)
            .collect();
        assert!(
            states.contains(&0x27),
            "drive never operation enabled: {states:x?}"
        );
        let ts = recording.timing().ts;
        assert!(
            log.count(SYNC) as f64 > 0.5 * 2.0 / ts.as_secs_f64(),
            "{} SYNCs in 2 s of operation at Ts = {ts:?}",
            log.count(SYNC)
        );

        // The plant link carries only ground truth.
        let plant = &recording.plant;
        assert!(
            plant.count(PLANT_STATE) > 0,
            "no plant state on the plant link"
        );
        assert!(
            plant.records.iter().all(|r| r.is(PLANT_STATE)),
            "unexpected frames on the plant link"
        );

        for name in ALL {
            assert_exit(&recording, name, 0);
        }
    }
);
