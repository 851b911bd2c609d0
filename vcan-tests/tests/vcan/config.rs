//! Other interface names and node IDs, from a configuration file alone (nothing hard-codes
//! vcan0, vcan1 or the default node IDs).

use std::process::Command;
use std::time::Duration;

use vcan_tests::canopen::{Nodes, SYNC, heartbeat_id};
use vcan_tests::capture::Candump;
use vcan_tests::configs;
use vcan_tests::env::tool;
use vcan_tests::iface;
use vcan_tests::process::run_ok;
use vcan_tests::rig::{ALL, Rig, RigSpec};

use crate::util::{assert_exit, states_published};

/// vcan interfaces made for one test, removed when it ends (pass or fail).
struct ExtraIfaces(Vec<String>);

impl ExtraIfaces {
    fn create(specs: &[(&str, u32)]) -> ExtraIfaces {
        let ip = tool("ip");
        let mut made = ExtraIfaces(Vec::new());
        for &(name, mtu) in specs {
            if iface::lookup(name).is_none() {
                let mut add = Command::new(&ip);
                add.args(["link", "add", "dev", name, "type", "vcan"]);
                run_ok(add, Duration::from_secs(10));
                made.0.push(name.to_owned());
            }
            let mut set = Command::new(&ip);
            set.args(["link", "set", "dev", name, "mtu", &mtu.to_string(), "up"]);
            run_ok(set, Duration::from_secs(10));
            iface::require(name);
        }
        made
    }
}

impl Drop for ExtraIfaces {
    fn drop(&mut self) {
        for name in &self.0 {
            let _ = Command::new("ip")
                .args(["link", "delete", "dev", name])
                .status();
        }
    }
}

vcan_test!(interfaces_and_node_ids_come_from_the_config_file, |dir| {
    let (control, plant_link) = ("pendbus0", "pendlink0");
    let _ifaces = ExtraIfaces::create(&[(control, 16), (plant_link, iface::CANFD_MTU)]);
    let nodes = Nodes {
        drive: 5,
        cart_encoder: 6,
        pendulum_encoder: 7,
    };
    // Whatever lands on the default buses is recorded too: nothing may.
    let default_control = Candump::start(dir.path(), "vcan0");
    let default_plant = Candump::start(dir.path(), "vcan1");
    let spec = RigSpec {
        control: control.into(),
        plant_link: plant_link.into(),
        nodes,
        config: Some(configs::other_bus(control, plant_link, &nodes)),
        iface_args: false,
        ..RigSpec::default()
    };
    let mut rig = Rig::start(dir, spec);
    rig.wait_balancing();
    rig.hold(Duration::from_secs(2), &ALL);
    let recording = rig.stop();
    let on_vcan0 = default_control.stop();
    let on_vcan1 = default_plant.stop();

    assert!(
        on_vcan0.records.is_empty() && on_vcan1.records.is_empty(),
        "frames on the default buses: {} on vcan0, {} on vcan1 (first: {:?})",
        on_vcan0.records.len(),
        on_vcan1.records.len(),
        on_vcan0.records.first().or(on_vcan1.records.first())
    );
    let log = &recording.control;
    for (what, id) in [
        ("SYNC", SYNC),
        ("drive TPDO1", nodes.drive_tpdo1()),
        ("drive RPDO1", nodes.drive_rpdo1()),
        ("cart encoder TPDO1", nodes.cart_tpdo1()),
        ("pendulum encoder TPDO1", nodes.pendulum_tpdo1()),
        ("drive heartbeat", heartbeat_id(nodes.drive)),
    ] {
        assert!(log.count(id) > 0, "no {what} ({id:03X}) on {control}");
    }
    let defaults = Nodes::default();
    for id in [
        defaults.drive_tpdo1(),
        defaults.drive_rpdo1(),
        defaults.cart_tpdo1(),
        defaults.pendulum_tpdo1(),
        heartbeat_id(defaults.drive),
        heartbeat_id(defaults.cart_encoder),
        heartbeat_id(defaults.pendulum_encoder),
    ] {
        assert_eq!(log.count(id), 0, "a default COB-ID {id:03X} on {control}");
    }
    // The 2 s held, at least half of what the drive publishes in them.
    let published = states_published(&recording, Duration::from_secs(2));
    assert!(
        recording.plant.records.len() as f64 >= 0.5 * published,
        "{} frames of ground truth on {plant_link}, where the drive publishes {published:.0} in 2 s",
        recording.plant.records.len()
    );
    for name in ALL {
        assert_exit(&recording, name, 0);
    }
});
