//! The rig's frames as the tests read them from candump logs.
//!
//! Deliberately independent of the programs under test: the COB-IDs follow CANopen's predefined
//! connection set from the node IDs, and the few payloads the tests judge (heartbeat state,
//! statusword and velocity actual, controlword and target, encoder position value) are decoded
//! here from their CiA 301 / 402 / 406 layouts. The plant link's ground truth uses the
//! `protocol` crate's definition, since that frame is the project's own.

use std::time::Duration;

use protocol::plant_link::PlantState;

use crate::candump::{Log, Record};

/// NMT node control.
pub const NMT: u16 = 0x000;
/// SYNC.
pub const SYNC: u16 = 0x080;
/// The plant link's ground-truth state frame (CAN FD).
pub const PLANT_STATE: u16 = 0x010;

/// NMT states in a heartbeat (CiA 301).
pub mod nmt_state {
    pub const BOOT_UP: u8 = 0x00;
    pub const STOPPED: u8 = 0x04;
    pub const OPERATIONAL: u8 = 0x05;
    pub const PRE_OPERATIONAL: u8 = 0x7F;
}

/// EMCY error codes the tests look for.
pub mod emcy {
    /// Heartbeat or life guard error.
    pub const HEARTBEAT: u16 = 0x8130;
    /// RPDO timeout.
    pub const RPDO_TIMEOUT: u16 = 0x8250;
}

/// The node IDs of the rig (defaults: drive 1, cart encoder 2, pendulum encoder 3).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Nodes {
    pub drive: u8,
    pub cart_encoder: u8,
    pub pendulum_encoder: u8,
}

impl Default for Nodes {
    fn default() -> Self {
        Nodes {
            drive: 1,
            cart_encoder: 2,
            pendulum_encoder: 3,
        }
    }
}

impl Nodes {
    /// The slaves of a catalogue.
    pub fn of(catalogue: &protocol::catalogue::Catalogue) -> Nodes {
        Nodes {
            drive: catalogue.nodes.drive.get(),
            cart_encoder: catalogue.nodes.cart_encoder.get(),
            pendulum_encoder: catalogue.nodes.pendulum_encoder.get(),
        }
    }

    /// The three slave nodes.
    pub fn all(&self) -> [u8; 3] {
        [self.drive, self.cart_encoder, self.pendulum_encoder]
    }

    /// The encoder nodes.
    pub fn encoders(&self) -> [u8; 2] {
        [self.cart_encoder, self.pendulum_encoder]
    }

    /// Drive TPDO1: statusword + velocity actual.
    pub fn drive_tpdo1(&self) -> u16 {
        0x180 + u16::from(self.drive)
    }

    /// Drive RPDO1: controlword + target velocity (the controller's command).
    pub fn drive_rpdo1(&self) -> u16 {
        0x200 + u16::from(self.drive)
    }

    /// Cart encoder TPDO1: position value.
    pub fn cart_tpdo1(&self) -> u16 {
        0x180 + u16::from(self.cart_encoder)
    }

    /// Pendulum encoder TPDO1: position value.
    pub fn pendulum_tpdo1(&self) -> u16 {
        0x180 + u16::from(self.pendulum_encoder)
    }

    /// The encoders' TPDO1s.
    pub fn encoder_tpdos(&self) -> [u16; 2] {
        [self.cart_tpdo1(), self.pendulum_tpdo1()]
    }
}

/// Heartbeat (and boot-up) COB-ID of `node`.
pub fn heartbeat_id(node: u8) -> u16 {
    0x700 + u16::from(node)
}

/// EMCY COB-ID of `node`.
pub fn emcy_id(node: u8) -> u16 {
    0x080 + u16::from(node)
}

/// The NMT state in a heartbeat or boot-up frame (one byte).
pub fn heartbeat_state(record: &Record) -> Option<u8> {
    match record.data.as_slice() {
        [state] => Some(*state),
        _ => None,
    }
}

/// The EMCY error code of an emergency frame (8 bytes; an empty EMCY is "error reset").
pub fn emcy_code(record: &Record) -> Option<u16> {
    (record.data.len() == 8).then(|| u16::from_le_bytes([record.data[0], record.data[1]]))
}

fn u16_at(data: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([data[at], data[at + 1]])
}

fn i32_at(data: &[u8], at: usize) -> i32 {
    i32::from_le_bytes([data[at], data[at + 1], data[at + 2], data[at + 3]])
}

/// Drive TPDO1: statusword (0x6041) and velocity actual (0x606C, µm/s).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DriveStatus {
    pub statusword: u16,
    pub velocity_um_s: i32,
}

impl DriveStatus {
    /// Decode a 6-byte drive TPDO1.
    pub fn decode(record: &Record) -> Option<DriveStatus> {
        (record.data.len() == 6).then(|| DriveStatus {
            statusword: u16_at(&record.data, 0),
            velocity_um_s: i32_at(&record.data, 2),
        })
    }

    /// CiA 402 "operation enabled".
    pub fn operation_enabled(&self) -> bool {
        self.statusword & 0x6F == 0x27
    }

    /// CiA 402 "fault".
    pub fn fault(&self) -> bool {
        self.statusword & 0x4F == 0x08
    }
}

/// Drive RPDO1: controlword (0x6040) and target velocity (0x60FF, µm/s).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DriveCommand {
    pub controlword: u16,
    pub target_um_s: i32,
}

impl DriveCommand {
    /// Decode a 6-byte drive RPDO1.
    pub fn decode(record: &Record) -> Option<DriveCommand> {
        (record.data.len() == 6).then(|| DriveCommand {
            controlword: u16_at(&record.data, 0),
            target_um_s: i32_at(&record.data, 2),
        })
    }

    /// The controlword asks for operation enabled (enable operation, no quick stop, no halt).
    pub fn enables(&self) -> bool {
        self.controlword & 0x8F == 0x0F
    }

    /// The controlword takes the drive out of operation enabled (quick stop, disable voltage,
    /// shutdown, disable operation): the second half of a safe stop.
    pub fn is_stop(&self) -> bool {
        !self.enables()
    }
}

/// An encoder's position value (0x6004, 32 bits).
pub fn position_value(record: &Record) -> Option<i32> {
    (record.data.len() == 4).then(|| i32_at(&record.data, 0))
}

/// Ground truth from the plant link, at the instant it was true: the frame's stamp (the
/// drive's clock is the kernel's realtime clock, as candump's), or its receive time when it
/// carries none.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthSample {
    pub time: Duration,
    pub state: PlantState,
}

impl TruthSample {
    /// Cart position [m].
    pub fn cart_m(&self) -> f64 {
        self.state.position[0]
    }

    /// Pendulum angle from upright [degrees].
    pub fn angle_deg(&self) -> f64 {
        self.state.position[1].to_degrees()
    }

    /// Cart velocity [m/s].
    pub fn cart_velocity_m_s(&self) -> f64 {
        self.state.velocity[0]
    }
}

/// Every plant state frame of a plant-link log, decoded.
///
/// # Panics
/// A plant state frame does not decode (the plant link is the project's own; a bad frame is a
/// bug).
pub fn truth(log: &Log) -> Vec<TruthSample> {
    rig_truth(log, 0)
}

/// Every plant state frame of rig block `block` in a plant-link log (ID 0x010 + `block`),
/// decoded.
///
/// # Panics
/// As [`truth`].
pub fn rig_truth(log: &Log, block: u8) -> Vec<TruthSample> {
    let id = PLANT_STATE + u16::from(block);
    log.records
        .iter()
        .filter(|r| r.is(id))
        .map(|r| {
            let state = PlantState::from_bytes(&r.data)
                .unwrap_or_else(|e| panic!("bad plant state frame {r}: {e:?}"));
            let time = match state.stamp_ns {
                0 => r.time,
                ns => Duration::from_nanos(ns).min(r.time),
            };
            TruthSample { time, state }
        })
        .collect()
}

/// Records with identifier `id` received in `[from, until)`.
pub fn between(log: &Log, id: u16, from: Duration, until: Duration) -> Vec<&Record> {
    log.with_id(id)
        .filter(|r| r.time >= from && r.time < until)
        .collect()
}

#[cfg(test)]
mod test {
    use super::*;
    use crate::candump::parse_line;

    #[test]
    fn drive_frames() {
        let status = parse_line("(1.000000) vcan0 181#3706E8030000").unwrap();
        let status = DriveStatus::decode(&status).unwrap();
        assert_eq!(status.statusword, 0x0637);
        assert!(status.operation_enabled());
        assert!(!status.fault());
        assert_eq!(status.velocity_um_s, 1000);

        let command = parse_line("(1.000000) vcan0 201#0F0018FCFFFF").unwrap();
        let command = DriveCommand::decode(&command).unwrap();
        assert_eq!((command.controlword, command.target_um_s), (0x0F, -1000));
        assert!(command.enables() && !command.is_stop());
        for (cw, target) in [(0x0F, 0), (0x0B, 5), (0x00, 5)] {
            let c = DriveCommand {
                controlword: cw,
                target_um_s: target,
            };
            assert_eq!(c.is_stop(), cw != 0x0F, "{c:?}");
        }
        let fault = parse_line("(1.000000) vcan0 181#08020000000000").unwrap();
        assert_eq!(DriveStatus::decode(&fault), None, "7 bytes is not a TPDO1");
    }

    #[test]
    fn heartbeat_emcy_and_encoder() {
        let hb = parse_line("(1.000000) vcan0 702#05").unwrap();
        assert_eq!(heartbeat_state(&hb), Some(nmt_state::OPERATIONAL));
        let emcy = parse_line("(1.000000) vcan0 081#5082110000000000").unwrap();
        assert_eq!(emcy_code(&emcy), Some(emcy::RPDO_TIMEOUT));
        let pos = parse_line("(1.000000) vcan0 183#FFFFFFFF").unwrap();
        assert_eq!(position_value(&pos), Some(-1));
        let nodes = Nodes::default();
        assert_eq!(
            (
                nodes.drive_tpdo1(),
                nodes.drive_rpdo1(),
                nodes.encoder_tpdos()
            ),
            (0x181, 0x201, [0x182, 0x183])
        );
        assert_eq!((heartbeat_id(3), emcy_id(1)), (0x703, 0x081));
    }

    #[test]
    fn plant_truth() {
        let state = PlantState {
            time_s: 1.5,
            position: [0.1, 2f64.to_radians()],
            velocity: [0.01, 0.0],
            acceleration: [0.0; 2],
            command: 0.5,
            flags: 0,
            stamp_ns: 0,
        };
        let hex: String = state
            .to_bytes()
            .iter()
            .map(|b| format!("{b:02X}"))
            .collect();
        let log = Log::parse(&format!("(2.000000) vcan1 010##5{hex}\n"), true);
        let truth = truth(&log);
        assert_eq!(truth.len(), 1);
        assert_eq!(truth[0].cart_m(), 0.1);
        assert!((truth[0].angle_deg() - 2.0).abs() < 1e-12);
        assert_eq!(truth[0].time, Duration::from_secs(2));
    }
}
