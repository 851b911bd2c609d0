//! Bad input on the live bus. cangen floods vcan0 with random IDs, lengths and data for 5 s
//! and at least 2000 foreign frames, and a burst of the rig's own COB-IDs with wrong lengths
//! goes out meanwhile: no program dies, the pendulum stays up or is safe-stopped with a logged
//! reason, and the programs report how many frames they ignored.

use std::process::Command;
use std::time::Duration;

use socketcan::{CanFrame, EmbeddedFrame, Socket, StandardId};
use vcan_tests::canopen::{DriveCommand, NMT, SYNC, heartbeat_id, truth};
use vcan_tests::env::tool;
use vcan_tests::process::Proc;
use vcan_tests::rig::{self, ALL, CONTROLLER, DRIVE, ENCODERS, Rig, RigSpec};

use crate::util::{assert_exit, tail};

const FLOOD: Duration = Duration::from_secs(5);
/// The flood goes on past [`FLOOD`] until the log holds this many foreign frames (a slow guest
/// runs cangen slower), at most [`FLOOD_MAX`].
const FLOOD_FRAMES: usize = 2000;
const FLOOD_MAX: Duration = Duration::from_secs(30);

/// The rig's COB-IDs with lengths their messages never have.
fn wrong_lengths(node: u8) -> Vec<(u16, usize)> {
    let drive = u16::from(node);
    vec![
        (SYNC, 2),
        (SYNC, 8),
        (NMT, 1),
        (NMT, 5),
        (0x180 + drive, 2),
        (0x180 + drive, 8),
        (0x182, 0),
        (0x182, 7),
        (0x183, 1),
        (0x183, 8),
        (0x200 + drive, 1),
        (0x200 + drive, 3),
        (0x080 + drive, 3),
        (0x580 + drive, 4),
        (0x600 + drive, 2),
        (heartbeat_id(node), 0),
        (heartbeat_id(2), 4),
    ]
}

vcan_test!(
    floods_and_wrong_lengths_neither_crash_nor_silently_upset_the_rig,
    |dir| {
        let mut rig = Rig::start(dir, RigSpec::default());
        let nodes = rig.spec.nodes;
        rig.wait_balancing();
        rig.hold(Duration::from_secs(1), &ALL);

        let flood_from = rig::wall_now();
        let cangen = tool("cangen");
        let mut generators: Vec<Proc> = [
            (
                "cangen-standard",
                vec!["-g", "1", "-I", "r", "-L", "r", "-D", "r"],
            ),
            (
                "cangen-extended",
                vec!["-g", "3", "-e", "-I", "r", "-L", "r", "-D", "r"],
            ),
            ("cangen-remote", vec!["-g", "7", "-R", "-I", "r", "-L", "r"]),
        ]
        .into_iter()
        .map(|(name, args)| {
            let mut command = Command::new(&cangen);
            command.arg(&rig.spec.control).args(args).arg("-i");
            Proc::spawn(name, command, dir.path())
        })
        .collect();

        // The burst of real COB-IDs with wrong lengths, 40 rounds, while the flood runs.
        let socket = socketcan::CanSocket::open(&rig.spec.control).expect("open the control bus");
        let mut burst = 0;
        for round in 0..40u8 {
            for (id, len) in wrong_lengths(nodes.drive) {
                let data: Vec<u8> = (0..len as u8).map(|i| i ^ round).collect();
                let frame = CanFrame::new(StandardId::new(id).unwrap(), &data).unwrap();
                if socket.write_frame(&frame).is_ok() {
                    burst += 1;
                }
            }
            rig.hold(Duration::from_millis(50), &[DRIVE, ENCODERS]);
        }
        let left = (flood_from + FLOOD).saturating_sub(rig::wall_now());
        rig.hold(left, &[DRIVE, ENCODERS]);
        let rig_ids = rig_ids(&nodes);
        let foreign_since = |log: &vcan_tests::candump::Log, until: Duration| {
            log.records
                .iter()
                .filter(|r| r.time >= flood_from && r.time < until)
                .filter(|r| r.standard_id().is_none_or(|id| !rig_ids.contains(&id)))
                .count()
        };
        while foreign_since(&rig.control.snapshot(), Duration::MAX) < FLOOD_FRAMES
            && rig::wall_now() < flood_from + FLOOD_MAX
        {
            rig.hold(Duration::from_millis(500), &[DRIVE, ENCODERS]);
        }
        for generator in &mut generators {
            generator.assert_running("flooding");
            generator.stop(Duration::from_secs(5));
        }
        let flood_until = rig::wall_now();
        rig.hold(Duration::from_secs(2), &[DRIVE, ENCODERS]);
        let controller_alive = rig.is_running(CONTROLLER);
        let stopped_at = rig::wall_now();
        let recording = rig.stop();
        let control = &recording.control;

        // The flood really was on the bus.
        let foreign = foreign_since(control, flood_until);
        eprintln!(
            "[bad_input] {foreign} frames during the {:.1} s flood, {burst} wrong-length frames sent",
            (flood_until - flood_from).as_secs_f64()
        );
        assert!(
            foreign >= FLOOD_FRAMES,
            "only {foreign} foreign frames during the flood"
        );

        // The pendulum stayed up, or the controller safe-stopped and said why.
        let enabled = rig::enabled_at(control, &nodes).expect("operation enabled");
        let worst = truth(&recording.plant)
            .into_iter()
            .filter(|t| t.time > enabled && t.time < stopped_at)
            .map(|t| t.angle_deg().abs())
            .fold(0.0, f64::max);
        let output = &recording.outputs[CONTROLLER];
        let stopped = control
            .with_id(nodes.drive_rpdo1())
            .filter(|r| r.time > flood_from && r.time < stopped_at)
            .filter_map(DriveCommand::decode)
            .any(|c| c.is_stop());
        eprintln!("[bad_input] peak |angle| {worst:.2}°, safe stop during the flood: {stopped}");
        if worst > 10.0 || stopped || !controller_alive {
            assert!(
                stopped,
                "the pendulum reached {worst:.1}° and the controller did not safe-stop"
            );
            let reason = output.to_ascii_lowercase();
            assert!(
                reason.contains("stop"),
                "the controller safe-stopped without a logged reason:\n{}",
                tail(output, 20)
            );
        }
        if controller_alive {
            let code = recording.exit(CONTROLLER).and_then(|s| s.code());
            assert!(
                matches!(code, Some(0 | 1)),
                "controller ended with {code:?}"
            );
        } else {
            assert_exit(&recording, CONTROLLER, 1);
        }
        assert_exit(&recording, DRIVE, 0);
        assert_exit(&recording, ENCODERS, 0);

        // Every program reports how many frames it ignored (as "ignored", "unknown" or
        // "malformed" counts).
        let counts = |l: &str| {
            ["ignored", "unknown", "malformed"]
                .iter()
                .any(|w| l.contains(w))
                && l.chars().any(|c| c.is_ascii_digit())
        };
        for name in ALL {
            let text = recording.outputs[name].to_ascii_lowercase();
            assert!(
                text.lines().any(counts),
                "{name} reports no ignored-frame count:\n{}",
                tail(&recording.outputs[name], 20)
            );
        }
    }
);

/// Every COB-ID of the rig's own nodes and messages.
fn rig_ids(nodes: &vcan_tests::canopen::Nodes) -> Vec<u16> {
    let mut ids = vec![NMT, SYNC, nodes.drive_tpdo1(), nodes.drive_tpdo1() + 0x100];
    ids.extend([nodes.drive_rpdo1(), heartbeat_id(127)]);
    ids.extend(nodes.encoder_tpdos());
    for node in nodes.all() {
        ids.extend([heartbeat_id(node), 0x080 + u16::from(node)]);
        ids.extend([0x580 + u16::from(node), 0x600 + u16::from(node)]);
    }
    ids
}
