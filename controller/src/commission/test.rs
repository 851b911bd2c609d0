//! Commissioning against a strict in-memory device: it keeps CiA 301's rules for PDO
//! parameters (no COB-ID change while valid, no entry write while mapped, no count above what
//! it stages), refuses writes to read-only objects and lacks what its description lacks.

use std::collections::BTreeMap;

use protocol::catalogue::Catalogue;
use protocol::cia402::ModeOfOperation;
use protocol::od::{self, ObjectAddr};
use protocol::pdo::{MappingEntry, PdoCobIdEntry};
use protocol::sdo::{AbortCode, widen_u32};

use super::*;

/// A device's dictionary: `(index, sub) → little-endian bytes`.
#[derive(Debug, Clone)]
struct Device {
    objects: BTreeMap<(u16, u8), Vec<u8>>,
    read_only: Vec<(u16, u8)>,
    /// Writes that are accepted and then ignored (a device that does not keep a value).
    ignored: Vec<(u16, u8)>,
    /// Writes refused with a given abort.
    refuse: Vec<((u16, u8), AbortCode)>,
    writes: Vec<(u16, u8, u32)>,
}

fn le(value: u32, len: usize) -> Vec<u8> {
    value.to_le_bytes()[..len].to_vec()
}

impl Device {
    /// A drive as a vendor ships it: controlword alone in RPDO1, target velocity in RPDO2,
    /// statusword alone in TPDO1 on change, position and velocity actual in TPDO2 on a timer,
    /// no deadline, heartbeat off; four PDOs each way.
    fn factory_drive() -> Device {
        let node = 1u32;
        let mut d = Device {
            objects: BTreeMap::new(),
            read_only: vec![(0x1000, 0)],
            ignored: Vec::new(),
            refuse: Vec::new(),
            writes: Vec::new(),
        };
        d.set(0x1000, 0, 0x0002_0192, 4);
        d.set(0x1005, 0, 0x80, 4);
        d.set(0x1017, 0, 0, 2);
        d.set(0x1016, 0, 1, 1);
        d.set(0x1016, 1, 0, 4);
        d.set(0x6060, 0, 0, 1);
        d.set(0x60FF, 0, 0, 4);
        let rpdo = [vec![0x6040_0010], vec![0x60FF_0020], vec![], vec![]];
        for (i, map) in rpdo.iter().enumerate() {
            let n = i as u16;
            let valid = if map.is_empty() {
                PdoCobIdEntry::NOT_VALID
            } else {
                0
            };
            d.set(0x1400 + n, 1, valid | (0x200 + 0x100 * n as u32 + node), 4);
            d.set(0x1400 + n, 2, 255, 1);
            d.set(0x1400 + n, 5, 0, 2);
            d.pdo_map(0x1600 + n, map);
        }
        let tpdo = [
            (vec![0x6041_0010], 255, 0),
            (vec![0x6064_0020, 0x606C_0020], 254, 10),
            (vec![], 255, 0),
            (vec![], 255, 0),
        ];
        for (i, (map, kind, timer)) in tpdo.iter().enumerate() {
            let n = i as u16;
            let valid = if map.is_empty() {
                PdoCobIdEntry::NOT_VALID
            } else {
                0
            };
            d.set(
                0x1800 + n,
                1,
                valid | PdoCobIdEntry::NO_RTR | (0x180 + 0x100 * n as u32 + node),
                4,
            );
            d.set(0x1800 + n, 2, *kind, 1);
            d.set(0x1800 + n, 3, 0, 2);
            d.set(0x1800 + n, 5, *timer, 2);
            d.pdo_map(0x1A00 + n, map);
        }
        d
    }

    /// An encoder with one TPDO (position on an event timer) and no RPDOs.
    fn factory_encoder(node: u32) -> Device {
        let mut d = Device {
            objects: BTreeMap::new(),
            read_only: Vec::new(),
            ignored: Vec::new(),
            refuse: Vec::new(),
            writes: Vec::new(),
        };
        d.set(0x1005, 0, 0x80, 4);
        d.set(0x1017, 0, 0, 2);
        d.set(0x1800, 1, PdoCobIdEntry::NO_RTR | (0x180 + node), 4);
        d.set(0x1800, 2, 254, 1);
        d.set(0x1800, 5, 100, 2);
        d.pdo_map(0x1A00, &[0x6004_0020]);
        d.set(0x6003, 0, 0, 4);
        d
    }

    fn set(&mut self, index: u16, sub: u8, value: u32, len: usize) {
        self.objects.insert((index, sub), le(value, len));
    }

    fn pdo_map(&mut self, index: u16, entries: &[u32]) {
        self.set(index, 0, entries.len() as u32, 1);
        for sub in 1..=8u8 {
            let e = entries.get(usize::from(sub) - 1).copied().unwrap_or(0);
            self.set(index, sub, e, 4);
        }
    }

    fn get(&self, index: u16, sub: u8) -> Option<u32> {
        self.objects.get(&(index, sub)).map(|b| {
            let mut raw = [0u8; 4];
            raw[..b.len()].copy_from_slice(b);
            u32::from_le_bytes(raw)
        })
    }

    fn has_index(&self, index: u16) -> bool {
        self.objects.keys().any(|(i, _)| *i == index)
    }

    fn serve(&mut self, transfer: Transfer) -> Reply {
        let addr = transfer.addr();
        let key = (addr.index.0, addr.sub);
        if !self.has_index(key.0) {
            return Reply::Abort(AbortCode::OBJECT_DOES_NOT_EXIST);
        }
        let Some(held) = self.objects.get(&key).cloned() else {
            return Reply::Abort(AbortCode::SUBINDEX_DOES_NOT_EXIST);
        };
        match transfer {
            Transfer::Upload(_) => Reply::Data(held),
            Transfer::Download(_, data) => {
                if let Some((_, code)) = self.refuse.iter().find(|(k, _)| *k == key) {
                    return Reply::Abort(*code);
                }
                if self.read_only.contains(&key) {
                    return Reply::Abort(AbortCode::READ_ONLY);
                }
                if data.as_bytes().len() != held.len() {
                    return Reply::Abort(AbortCode::LENGTH_MISMATCH);
                }
                let value = widen_u32(data.as_bytes()).unwrap_or(0);
                if let Err(code) = self.pdo_rules(key, value) {
                    return Reply::Abort(code);
                }
                self.writes.push((key.0, key.1, value));
                if !self.ignored.contains(&key) {
                    self.objects.insert(key, data.as_bytes().to_vec());
                }
                Reply::Written
            }
        }
    }

    /// CiA 301's rules for PDO parameter writes.
    fn pdo_rules(&self, (index, sub): (u16, u8), value: u32) -> Result<(), AbortCode> {
        let comm_valid = |comm: u16| {
            self.get(comm, 1)
                .is_some_and(|raw| PdoCobIdEntry(raw).is_valid())
        };
        match index {
            0x1400..=0x15FF | 0x1800..=0x19FF if sub == 1 => {
                let held = self.get(index, 1).unwrap_or(0);
                let both_valid = PdoCobIdEntry(held).is_valid() && PdoCobIdEntry(value).is_valid();
                if both_valid && (held & 0x7FF) != (value & 0x7FF) {
                    return Err(AbortCode::INVALID_VALUE);
                }
                Ok(())
            }
            0x1400..=0x15FF | 0x1800..=0x19FF if sub == 2 && comm_valid(index) => {
                Err(AbortCode::UNSUPPORTED_ACCESS)
            }
            0x1600..=0x17FF | 0x1A00..=0x1BFF => {
                let comm = index - 0x200;
                if comm_valid(comm) {
                    return Err(AbortCode::UNSUPPORTED_ACCESS);
                }
                let count = self.get(index, 0).unwrap_or(0);
                if sub > 0 && count != 0 {
                    return Err(AbortCode::UNSUPPORTED_ACCESS);
                }
                Ok(())
            }
            _ => Ok(()),
        }
    }
}

/// Run a node's plan against `device` to its end.
fn commission(plan: &NodePlan, device: &mut Device) -> Result<Tally, CommissionError> {
    let mut c = Commissioning::new(plan);
    let mut reply = None;
    for _ in 0..10_000 {
        match c.next(reply) {
            Next::Transfer(t) => reply = Some(device.serve(t)),
            Next::Done(tally) => return Ok(tally),
            Next::Failed(e) => return Err(e),
        }
    }
    panic!("commissioning did not end");
}

fn targets() -> Targets {
    Targets {
        heartbeat_period_ms: 100,
        heartbeat_timeout_ms: 350,
        rpdo_deadline_ms: 30,
        mode: i8::from(ModeOfOperation::CyclicSynchronousVelocity),
        target: od::TARGET_VELOCITY.sub(0),
        preset_counts: [0, -2048],
        pdo_counts: [(4, 4); 3],
    }
}

fn plans() -> [NodePlan; 3] {
    plan(&Catalogue::cart(), &targets())
}

fn entries(d: &Device, map: u16) -> Vec<u32> {
    let n = d.get(map, 0).unwrap();
    (1..=n as u8).map(|s| d.get(map, s).unwrap()).collect()
}

#[test]
fn a_factory_drive_ends_up_holding_the_catalogue() {
    let [drive, _, _] = plans();
    let mut d = Device::factory_drive();
    let tally = commission(&drive, &mut d).unwrap();
    let cat = Catalogue::cart();
    let want = |m: &protocol::pdo::PdoMapping| m.entries().iter().map(|e| e.0).collect::<Vec<_>>();
    assert_eq!(entries(&d, 0x1600), want(&cat.drive_rpdo1.mapping));
    assert_eq!(entries(&d, 0x1A00), want(&cat.drive_tpdo1.mapping));
    assert_eq!(entries(&d, 0x1A01), want(&cat.drive_tpdo2.mapping));
    assert_eq!(d.get(0x1400, 1), Some(PdoCobIdEntry::NO_RTR | 0x201));
    assert_eq!(d.get(0x1400, 2), Some(255));
    assert_eq!(d.get(0x1400, 5), Some(30));
    // The RTR bit the device keeps set is left alone.
    assert_eq!(d.get(0x1800, 1), Some(PdoCobIdEntry::NO_RTR | 0x181));
    assert_eq!(d.get(0x1800, 2), Some(1));
    assert_eq!(d.get(0x1801, 1), Some(PdoCobIdEntry::NO_RTR | 0x281));
    assert_eq!(d.get(0x1801, 2), Some(1));
    assert_eq!(d.get(0x1801, 5), Some(0));
    // RPDO2 (target velocity) is not the catalogue's: disabled.
    assert!(!PdoCobIdEntry(d.get(0x1401, 1).unwrap()).is_valid());
    assert_eq!(d.get(0x1017, 0), Some(100));
    assert_eq!(d.get(0x6060, 0), Some(9));
    assert_eq!(d.get(0x1016, 1), Some(127 << 16 | 350));
    assert_eq!(tally.disabled, 1);
    // The last write is the heartbeat consumer: from then on the drive watches the master.
    assert_eq!(d.writes.last().map(|w| (w.0, w.1)), Some((0x1016, 1)));
    // The RPDO1 sequence follows CiA 301: invalid, count 0, entries, count, type, deadline, valid.
    let rpdo1: Vec<(u16, u8, u32)> = d
        .writes
        .iter()
        .copied()
        .filter(|w| w.0 == 0x1400 || w.0 == 0x1600)
        .collect();
    assert_eq!(
        rpdo1,
        vec![
            (
                0x1400,
                1,
                PdoCobIdEntry::NOT_VALID | PdoCobIdEntry::NO_RTR | 0x201
            ),
            (0x1600, 0, 0),
            (0x1600, 1, 0x6040_0010),
            (0x1600, 2, 0x60FF_0020),
            (0x1600, 0, 2),
            (0x1400, 2, 255),
            (0x1400, 5, 30),
            (0x1400, 1, PdoCobIdEntry::NO_RTR | 0x201),
        ]
    );
    assert_eq!(tally.writes as usize, d.writes.len());
}

#[test]
fn a_commissioned_node_is_only_read() {
    let [drive, cart, _] = plans();
    let mut d = Device::factory_drive();
    commission(&drive, &mut d).unwrap();
    d.writes.clear();
    let again = commission(&drive, &mut d).unwrap();
    assert_eq!(d.writes, vec![]);
    assert_eq!(again.writes, 0);
    assert_eq!(again.disabled, 0);

    let mut e = Device::factory_encoder(2);
    let first = commission(&cart, &mut e).unwrap();
    assert!(first.writes > 0);
    e.writes.clear();
    commission(&cart, &mut e).unwrap();
    // Only the preset, which sets the position whenever it is written.
    assert_eq!(e.writes, vec![(0x6003, 0, 0)]);
}

#[test]
fn an_encoder_without_rpdos_or_inhibit_time_is_commissioned() {
    let [_, _, pendulum] = plans();
    let mut e = Device::factory_encoder(3);
    let tally = commission(&pendulum, &mut e).unwrap();
    assert_eq!(e.get(0x1800, 2), Some(1));
    assert_eq!(e.get(0x1800, 5), Some(0));
    assert_eq!(e.get(0x6003, 0), Some((-2048i32) as u32));
    assert_eq!(e.get(0x1017, 0), Some(100));
    // RPDO1..4 and TPDO2..4 are not there: nothing to disable.
    assert_eq!(tally.absent, 7);
    // Sub 3 (inhibit time) is absent and never written.
    assert!(!e.writes.iter().any(|w| w.0 == 0x1800 && w.1 == 3));
}

#[test]
fn a_refused_write_names_the_object_the_value_and_the_abort() {
    let [drive, _, _] = plans();
    let mut d = Device::factory_drive();
    d.refuse.push(((0x6060, 0), AbortCode::INVALID_VALUE));
    let error = commission(&drive, &mut d).unwrap_err();
    assert_eq!(
        error.to_string(),
        "writing 0x9 to 0x6060:00 (mode of operation) was refused: abort 0x06090030 \
         (invalid value for parameter)"
    );
}

#[test]
fn a_value_the_device_does_not_keep_is_reported() {
    let [drive, _, _] = plans();
    let mut d = Device::factory_drive();
    d.ignored.push((0x1017, 0));
    let error = commission(&drive, &mut d).unwrap_err();
    assert_eq!(
        error,
        CommissionError::NotKept {
            addr: od::PRODUCER_HEARTBEAT_TIME.sub(0),
            what: "producer heartbeat time".into(),
            want: "0x64".into(),
            got: "0x0".into(),
        }
    );
}

#[test]
fn a_mapping_the_device_does_not_keep_is_reported() {
    let [drive, _, _] = plans();
    let mut d = Device::factory_drive();
    d.ignored.push((0x1600, 2));
    let error = commission(&drive, &mut d).unwrap_err();
    assert!(
        matches!(&error, CommissionError::NotKept { addr, .. } if *addr == ObjectAddr::new(0x1600, 2)),
        "{error}"
    );
}

#[test]
fn a_missing_pdo_the_catalogue_needs_is_an_error() {
    let [drive, _, _] = plans();
    let mut d = Device::factory_drive();
    d.objects.retain(|(i, _), _| *i != 0x1801 && *i != 0x1A01);
    let error = commission(&drive, &mut d).unwrap_err();
    assert_eq!(
        error,
        CommissionError::Unreadable {
            addr: ObjectAddr::new(0x1801, 1),
            what: "TPDO2".into(),
            code: AbortCode::OBJECT_DOES_NOT_EXIST.0,
            meaning: AbortCode::OBJECT_DOES_NOT_EXIST.description().unwrap(),
        }
    );
}

#[test]
fn the_plan_lists_every_pdo_number_once_per_direction() {
    let [drive, cart, _] = plans();
    let count = |p: &NodePlan, dir: Direction| {
        p.settings
            .iter()
            .filter(|s| match s {
                Setting::Pdo(p) => p.direction == dir,
                Setting::Disable { direction, .. } => *direction == dir,
                Setting::Value { .. } | Setting::Command { .. } => false,
            })
            .count()
    };
    for p in [&drive, &cart] {
        assert_eq!(count(p, Direction::Receive), 4);
        assert_eq!(count(p, Direction::Transmit), 4);
    }
    assert!(
        matches!(drive.settings.last(), Some(Setting::Value { addr, .. }) if addr.index == od::CONSUMER_HEARTBEAT_TIME)
    );
    let entry = MappingEntry(0x6004_0020);
    assert!(
        cart.settings
            .iter()
            .any(|s| matches!(s, Setting::Pdo(p) if p.entries == vec![entry]))
    );
}
