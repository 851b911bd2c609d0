//! The DBC and EDS files agree with the Rust catalogue, object constants and device tables.
//!
//! The DBC side decodes frames built by the Rust code with nothing but what the DBC file says
//! (start bit, length, signedness, float type, factor), so a layout or scaling drift fails.
//! The EDS side reads the files with a small INI reader and checks every entry against
//! `protocol::devices` and every default the catalogue fixes (COB-IDs, mappings, timers).

use std::collections::BTreeMap;
use std::path::Path;

use can_dbc::{ByteOrder, Dbc, MessageId, SignalExtendedValueType, ValueType};
use embedded_can::Frame;
use protocol::catalogue::{Catalogue, Message};
use protocol::cia402::{Controlword, Statusword};
use protocol::devices::{self, CompoundDescription, ObjectDescription};
use protocol::emcy::{EmcyRepr, ErrorCode};
use protocol::frame::TestFrame;
use protocol::heartbeat::{HeartbeatRepr, NmtState};
use protocol::nmt::{NmtCommand, NmtRepr};
use protocol::od::{self, Access, DataType, Index, ObjectAddr};
use protocol::plant_link::{self, PlantState};
use protocol::sdo::{SdoData, SdoRequest};
use protocol::sync::SyncRepr;
use protocol::{CobId, NodeId};

fn read(rel: &str) -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(rel);
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn dbc(rel: &str) -> Dbc {
    let text = read(rel);
    Dbc::try_from(text.as_str()).unwrap_or_else(|e| panic!("{rel}: {e:?}"))
}

// --- DBC ---------------------------------------------------------------------------------------

/// Decode signal `name` of message `id` from `data` as a DBC tool would, in physical units.
fn decode(dbc: &Dbc, id: u16, name: &str, data: &[u8]) -> f64 {
    let message_id = MessageId::Standard(id);
    let signal = dbc
        .signal_by_name(message_id, name)
        .unwrap_or_else(|| panic!("{id:#x}: no signal {name}"));
    assert_eq!(signal.byte_order, ByteOrder::LittleEndian, "{name}");
    let start = signal.start_bit as usize;
    let size = signal.size as usize;
    assert!(start + size <= data.len() * 8, "{name} beyond the payload");
    let mut raw: u64 = 0;
    for bit in 0..size {
        let b = start + bit;
        if data[b / 8] >> (b % 8) & 1 == 1 {
            raw |= 1 << bit;
        }
    }
    let value = match dbc.extended_value_type_for_signal(message_id, name) {
        Some(SignalExtendedValueType::IEEEdouble64bit) => f64::from_bits(raw),
        Some(SignalExtendedValueType::IEEEfloat32Bit) => f64::from(f32::from_bits(raw as u32)),
        _ => match signal.value_type {
            ValueType::Unsigned => raw as f64,
            ValueType::Signed => {
                let shift = 64 - size as u32;
                (((raw << shift) as i64) >> shift) as f64
            }
        },
    };
    value * signal.factor + signal.offset
}

fn message_size(dbc: &Dbc, id: u16) -> u64 {
    dbc.messages
        .iter()
        .find(|m| m.id == MessageId::Standard(id))
        .unwrap_or_else(|| panic!("DBC has no message {id:#x}"))
        .size
}

fn frame_of(c: &Catalogue, message: Message) -> (u16, Vec<u8>) {
    let frame: TestFrame = c.encode(&message).unwrap();
    let id = protocol::frame::frame_cob_id(&frame).unwrap().raw();
    (id, frame.data().to_vec())
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-12 * a.abs().max(b.abs()).max(1.0)
}

/// The names one DBC file gives the plant-specific signals.
struct PlantSignals {
    file: &'static str,
    catalogue: Catalogue,
    first_encoder: &'static str,
    target: &'static str,
}

const PLANTS: [PlantSignals; 2] = [
    PlantSignals {
        file: "dbc/pendulum.dbc",
        catalogue: Catalogue::cart(),
        first_encoder: "CartPosition",
        target: "TargetVelocity",
    },
    PlantSignals {
        file: "dbc/pendulum-rotary.dbc",
        catalogue: Catalogue::rotary(),
        first_encoder: "ArmAngle",
        target: "TargetVoltage",
    },
];

#[test]
fn dbc_decodes_the_catalogue_pdos_in_si_units() {
    for plant in &PLANTS {
        decodes_the_catalogue_pdos(plant);
    }
}

fn decodes_the_catalogue_pdos(plant: &PlantSignals) {
    let dbc = dbc(plant.file);
    let c = plant.catalogue;
    let s = c.scaling;

    let (id, data) = frame_of(
        &c,
        Message::DriveStatus {
            statusword: Statusword(0x0637),
            velocity_actual: -123_456,
        },
    );
    assert_eq!(id, c.drive_tpdo1_cob_id().raw());
    assert_eq!(message_size(&dbc, id), data.len() as u64);
    assert_eq!(decode(&dbc, id, "Statusword", &data), 1591.0);
    let v = decode(&dbc, id, "VelocityActual", &data);
    assert!(close(v, -123_456.0 * s.drive_velocity_per_unit), "{v}");

    let (id, data) = frame_of(
        &c,
        Message::DrivePosition {
            position_actual: 250_000,
        },
    );
    assert_eq!(id, c.drive_tpdo2_cob_id().raw());
    assert_eq!(message_size(&dbc, id), data.len() as u64);
    let x = decode(&dbc, id, "PositionActual", &data);
    assert!(close(x, 250_000.0 * s.drive_position_per_unit), "{x}");

    let (id, data) = frame_of(&c, Message::CartEncoder { position: -7_001 });
    assert_eq!(id, c.cart_encoder_tpdo1_cob_id().raw());
    assert_eq!(message_size(&dbc, id), data.len() as u64);
    let x = decode(&dbc, id, plant.first_encoder, &data);
    assert!(
        close(x, s.cart_encoder.to_si(-7_001)),
        "{}: {x}",
        plant.file
    );

    let (id, data) = frame_of(&c, Message::PendulumEncoder { position: 1024 });
    assert_eq!(id, c.pendulum_encoder_tpdo1_cob_id().raw());
    assert_eq!(message_size(&dbc, id), data.len() as u64);
    let phi = decode(&dbc, id, "PendulumAngle", &data);
    assert!(close(phi, s.pendulum_encoder.to_si(1024)), "{phi}");
    assert!((phi - std::f64::consts::FRAC_PI_2).abs() < 1e-12);

    let (id, data) = frame_of(
        &c,
        Message::DriveCommand {
            controlword: Controlword::enable_operation(),
            target: -100_000,
        },
    );
    assert_eq!(id, c.drive_rpdo1_cob_id().raw());
    assert_eq!(message_size(&dbc, id), data.len() as u64);
    assert_eq!(decode(&dbc, id, "Controlword", &data), 15.0);
    let v = decode(&dbc, id, plant.target, &data);
    assert!(
        close(v, -100_000.0 * s.drive_target_per_unit),
        "{}: {v}",
        plant.file
    );
}

#[test]
fn dbc_decodes_the_fixed_messages() {
    for plant in &PLANTS {
        decodes_the_fixed_messages(plant.file);
    }
}

fn decodes_the_fixed_messages(file: &str) {
    let dbc = dbc(file);
    let c = Catalogue::default();
    let n = c.nodes;

    let (id, data) = frame_of(
        &c,
        Message::Nmt(NmtRepr {
            command: NmtCommand::Start,
            target: Some(n.drive),
        }),
    );
    assert_eq!((id, message_size(&dbc, id)), (0, 2));
    assert_eq!(decode(&dbc, id, "NMT_CommandSpecifier", &data), 1.0);
    assert_eq!(decode(&dbc, id, "NMT_NodeId", &data), 1.0);

    let (id, data) = frame_of(&c, Message::Sync(SyncRepr { counter: Some(17) }));
    assert_eq!(id, c.sync.cob_id.raw());
    assert_eq!(message_size(&dbc, id), 1);
    assert_eq!(decode(&dbc, id, "SYNC_Counter", &data), 17.0);

    let slaves = [n.drive, n.cart_encoder, n.pendulum_encoder];
    for node in slaves {
        let emcy = EmcyRepr::new(ErrorCode::RPDO_TIMEOUT);
        let (id, data) = frame_of(&c, Message::Emcy { node, emcy });
        assert_eq!(message_size(&dbc, id), 8, "EMCY of node {node}");
        assert_eq!(decode(&dbc, id, "EMCY_ErrorCode", &data), 33360.0);
        assert_eq!(decode(&dbc, id, "EMCY_ErrorRegister", &data), 17.0);

        let request = SdoRequest::Download {
            addr: od::PRODUCER_HEARTBEAT_TIME.var(),
            data: SdoData::u16(100),
        };
        let (id, data) = frame_of(&c, Message::SdoRequest { node, request });
        assert_eq!(message_size(&dbc, id), 8, "SDO request to node {node}");
        assert_eq!(decode(&dbc, id, "SDO_Index", &data), f64::from(0x1017));
        assert_eq!(decode(&dbc, id, "SDO_Data", &data), 100.0);
        let response_id = CobId::sdo_tx(node).raw();
        assert_eq!(message_size(&dbc, response_id), 8);
    }
    for node in slaves.into_iter().chain([n.master]) {
        let hb = HeartbeatRepr {
            node,
            state: NmtState::PreOperational,
        };
        let (id, data) = frame_of(&c, Message::Heartbeat(hb));
        assert_eq!(message_size(&dbc, id), 1, "heartbeat of node {node}");
        assert_eq!(decode(&dbc, id, "NMT_State", &data), 127.0);
    }
}

#[test]
fn dbc_describes_nothing_else_and_cycle_times_match() {
    for plant in &PLANTS {
        describes_nothing_else(plant.file, &plant.catalogue);
    }
}

fn describes_nothing_else(file: &str, c: &Catalogue) {
    let dbc = dbc(file);
    for m in &dbc.messages {
        let MessageId::Standard(raw) = m.id else {
            panic!("{}: extended ID", m.name)
        };
        let cob = CobId::new(raw).unwrap();
        assert!(
            c.describes(cob),
            "{} ({raw:#x}) is not in the catalogue",
            m.name
        );
        let cycle = match dbc.message_attribute(m.id, "GenMsgCycleTime") {
            Some(can_dbc::AttributeValue::Uint(v)) => *v as i64,
            Some(can_dbc::AttributeValue::Int(v)) => *v,
            _ => 0,
        };
        let expected = match cob.function().0 {
            protocol::FunctionCode::Heartbeat => i64::from(c.heartbeat.period_ms),
            protocol::FunctionCode::Sync | protocol::FunctionCode::Tpdo(_) => {
                i64::from(c.sync.period_us / 1000)
            }
            protocol::FunctionCode::Rpdo(_) => i64::from(c.sync.period_us / 1000),
            _ => 0,
        };
        assert_eq!(cycle, expected, "{file}: GenMsgCycleTime of {}", m.name);
    }
    assert_eq!(dbc.messages.len(), 2 + 3 + 5 + 6 + 4, "{file}");
}

#[test]
fn plant_link_dbc_decodes_the_plant_state() {
    let dbc = dbc("dbc/plant_link.dbc");
    let state = PlantState {
        time_s: 12.345,
        position: [-0.125, 0.031_25],
        velocity: [0.5, -2.75],
        acceleration: [12.5, -0.375],
        command: -3.5,
        flags: plant_link::flags::ROTARY,
        stamp_ns: 1_765_000_123_456,
    };
    let data = state.to_bytes();
    let id = plant_link::PLANT_STATE_ID.raw();
    assert_eq!(message_size(&dbc, id), plant_link::LEN as u64);
    assert_eq!(decode(&dbc, id, "Time", &data), state.time_s);
    assert_eq!(decode(&dbc, id, "Position0", &data), state.position[0]);
    assert_eq!(decode(&dbc, id, "Position1", &data), state.position[1]);
    assert_eq!(decode(&dbc, id, "Velocity0", &data), state.velocity[0]);
    assert_eq!(decode(&dbc, id, "Velocity1", &data), state.velocity[1]);
    assert_eq!(decode(&dbc, id, "Command", &data), f64::from(state.command));
    assert_eq!(decode(&dbc, id, "Flags", &data), f64::from(state.flags));
    assert_eq!(
        decode(&dbc, id, "Version", &data),
        f64::from(plant_link::VERSION)
    );
    assert_eq!(decode(&dbc, id, "Stamp", &data), 1_765_000_123_456.0);
    for (signal, value) in [("Acceleration0", 12.5), ("Acceleration1", -0.375)] {
        assert_eq!(decode(&dbc, id, signal, &data), value, "{signal}");
    }
}

// --- EDS ---------------------------------------------------------------------------------------

/// An INI file: section (lower case) → key (lower case) → value.
type Ini = BTreeMap<String, BTreeMap<String, String>>;

fn parse_ini(text: &str) -> Ini {
    let mut ini = Ini::new();
    let mut section: Option<String> = None;
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with(';') {
            continue;
        }
        if let Some(name) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
            let name = name.to_ascii_lowercase();
            assert!(
                !ini.contains_key(&name),
                "line {}: section [{name}] twice",
                n + 1
            );
            ini.insert(name.clone(), BTreeMap::new());
            section = Some(name);
            continue;
        }
        let (key, value) = line
            .split_once('=')
            .unwrap_or_else(|| panic!("line {}: not key=value: {line}", n + 1));
        let section = section
            .as_ref()
            .unwrap_or_else(|| panic!("line {}: key before any section", n + 1));
        let entries = ini.get_mut(section).unwrap();
        let key = key.trim().to_ascii_lowercase();
        assert!(
            entries
                .insert(key.clone(), value.trim().to_string())
                .is_none(),
            "line {}: {key} twice in [{section}]",
            n + 1
        );
    }
    ini
}

fn get<'a>(ini: &'a Ini, section: &str, key: &str) -> &'a str {
    ini.get(&section.to_ascii_lowercase())
        .unwrap_or_else(|| panic!("no section [{section}]"))
        .get(&key.to_ascii_lowercase())
        .unwrap_or_else(|| panic!("[{section}] has no {key}"))
}

fn parse_int(text: &str) -> i64 {
    let t = text.trim();
    let (neg, t) = match t.strip_prefix('-') {
        Some(rest) => (true, rest),
        None => (false, t),
    };
    let v = match t.strip_prefix("0x").or_else(|| t.strip_prefix("0X")) {
        Some(hex) => i64::from_str_radix(hex, 16),
        None => t.parse(),
    }
    .unwrap_or_else(|e| panic!("{text:?}: {e}"));
    if neg { -v } else { v }
}

/// Evaluate a CiA 306 default value for `node` (`$NODEID+0x180` and plain numbers).
fn default_value(text: &str, node: NodeId) -> i64 {
    let id = i64::from(node.get());
    let t = text.trim();
    match t.strip_prefix("$NODEID") {
        Some("") => id,
        Some(rest) => {
            let rest = rest.trim();
            let add = rest
                .strip_prefix('+')
                .unwrap_or_else(|| panic!("{text:?}: expected $NODEID+value"));
            id + parse_int(add)
        }
        None => parse_int(t),
    }
}

fn section_name(addr: ObjectAddr, compound: bool) -> String {
    if compound {
        format!("{:04X}sub{:X}", addr.index.0, addr.sub)
    } else {
        format!("{:04X}", addr.index.0)
    }
}

fn eds_access(a: Access) -> &'static str {
    a.eds_name()
}

struct Eds {
    ini: Ini,
    name: &'static str,
}

impl Eds {
    fn load(name: &'static str) -> Eds {
        Eds {
            ini: parse_ini(&read(&format!("eds/{name}"))),
            name,
        }
    }

    /// Every index listed in the three object lists, checking counts and sections.
    fn listed(&self) -> Vec<Index> {
        let mut all = Vec::new();
        for list in ["MandatoryObjects", "OptionalObjects", "ManufacturerObjects"] {
            let count = parse_int(get(&self.ini, list, "SupportedObjects"));
            for i in 1..=count {
                let index = Index(parse_int(get(&self.ini, list, &i.to_string())) as u16);
                let manufacturer = index.is_manufacturer_specific();
                assert_eq!(
                    list == "ManufacturerObjects",
                    manufacturer,
                    "{}: {index} listed in [{list}]",
                    self.name
                );
                assert!(!all.contains(&index), "{}: {index} listed twice", self.name);
                all.push(index);
            }
            let entries = self.ini[&list.to_ascii_lowercase()].len() as i64;
            assert_eq!(entries, count + 1, "{}: [{list}] has extra keys", self.name);
        }
        for mandatory in [od::DEVICE_TYPE, od::ERROR_REGISTER, od::IDENTITY] {
            assert!(all.contains(&mandatory), "{}: lacks {mandatory}", self.name);
        }
        all
    }

    fn value(&self, addr: ObjectAddr, compound: bool, node: NodeId) -> i64 {
        default_value(
            get(&self.ini, &section_name(addr, compound), "DefaultValue"),
            node,
        )
    }
}

/// Check one EDS against a device table: the same entries, types, access and mappability.
fn check_entries(
    eds: &Eds,
    table: &[ObjectDescription],
    compounds: &[CompoundDescription],
) -> usize {
    let listed = eds.listed();
    let mut checked = 0;
    for index in &listed {
        let top = format!("{:04X}", index.0);
        let object_type = parse_int(get(&eds.ini, &top, "ObjectType"));
        let compound = compounds.iter().find(|c| c.index == *index);
        match compound {
            Some(c) => {
                assert_eq!(
                    object_type,
                    if c.array { 8 } else { 9 },
                    "{}: [{top}]",
                    eds.name
                );
                assert_eq!(get(&eds.ini, &top, "ParameterName"), c.name, "{}", eds.name);
                let subs: Vec<&ObjectDescription> =
                    table.iter().filter(|d| d.addr.index == *index).collect();
                let sub_number = parse_int(get(&eds.ini, &top, "SubNumber"));
                assert_eq!(
                    sub_number as usize,
                    subs.len(),
                    "{}: [{top}] SubNumber",
                    eds.name
                );
            }
            None => assert_eq!(object_type, 7, "{}: [{top}] should be a VAR", eds.name),
        }
    }
    // Every section is an object of the table, and every entry of the table has a section.
    let object_sections = eds
        .ini
        .keys()
        .filter(|k| k.chars().next().is_some_and(|c| c.is_ascii_hexdigit()) && k.len() >= 4)
        .filter(|k| u16::from_str_radix(&k[..4], 16).is_ok())
        .count();
    let expected_sections = listed.len()
        + table
            .iter()
            .filter(|d| compounds.iter().any(|c| c.index == d.addr.index))
            .count();
    assert_eq!(
        object_sections, expected_sections,
        "{}: stray object sections",
        eds.name
    );
    for d in table {
        let compound = compounds.iter().any(|c| c.index == d.addr.index);
        assert!(
            listed.contains(&d.addr.index),
            "{}: {} not listed",
            eds.name,
            d.addr
        );
        let section = section_name(d.addr, compound);
        let field = |key| get(&eds.ini, &section, key);
        assert_eq!(field("ParameterName"), d.name, "{}: [{section}]", eds.name);
        assert_eq!(
            parse_int(field("ObjectType")),
            7,
            "{}: [{section}]",
            eds.name
        );
        assert_eq!(
            DataType::from_code(parse_int(field("DataType")) as u16),
            d.data_type,
            "{}: [{section}] DataType",
            eds.name
        );
        assert_eq!(
            field("AccessType"),
            eds_access(d.access),
            "{}: [{section}] AccessType",
            eds.name
        );
        assert_eq!(
            parse_int(field("PDOMapping")) == 1,
            d.pdo_mappable,
            "{}: [{section}] PDOMapping",
            eds.name
        );
        // Every default parses as its type.
        let default = field("DefaultValue");
        if d.data_type == DataType::VisibleString {
            assert!(default.is_ascii(), "{}: [{section}] {default:?}", eds.name);
        } else if d.data_type == DataType::Real32 {
            let v: f32 = default
                .parse()
                .unwrap_or_else(|e| panic!("[{section}]: {e}"));
            assert!(v.is_finite());
        } else {
            let v = default_value(default, NodeId::MAX);
            let bits = u32::from(d.data_type.bits().unwrap());
            let (lo, hi) = if d.data_type.is_signed() {
                (-(1i64 << (bits - 1)), (1i64 << (bits - 1)) - 1)
            } else {
                (0, (1i64 << bits) - 1)
            };
            assert!(
                (lo..=hi).contains(&v),
                "{}: [{section}] {v} out of range",
                eds.name
            );
        }
        checked += 1;
    }
    checked
}

/// Check a PDO's EDS defaults against the catalogue.
fn check_pdo(
    eds: &Eds,
    node: NodeId,
    communication: Index,
    mapping: Index,
    settings: &protocol::catalogue::PdoSettings,
    cob: CobId,
    transmit: bool,
) {
    let raw_cob = eds.value(communication.sub(1), true, node);
    let flags = if transmit { 0x4000_0000 } else { 0 };
    assert_eq!(
        raw_cob,
        i64::from(cob.raw()) | flags,
        "{}: {communication}:01",
        eds.name
    );
    assert_eq!(
        eds.value(communication.sub(2), true, node),
        i64::from(settings.transmission_type),
        "{}: {communication}:02",
        eds.name
    );
    assert_eq!(
        eds.value(communication.sub(5), true, node),
        i64::from(settings.event_timer_ms),
        "{}: {communication}:05",
        eds.name
    );
    let entries = settings.mapping.entries();
    assert_eq!(
        eds.value(mapping.sub(0), true, node),
        entries.len() as i64,
        "{}: {mapping}:00",
        eds.name
    );
    for sub in 1..=8u8 {
        let expected = entries.get(usize::from(sub - 1)).map_or(0, |e| e.0);
        assert_eq!(
            eds.value(mapping.sub(sub), true, node),
            i64::from(expected),
            "{}: {mapping}:{sub:02x}",
            eds.name
        );
    }
}

fn check_communication_defaults(eds: &Eds, c: &Catalogue, node: NodeId, device_type: u32) {
    assert_eq!(
        eds.value(od::DEVICE_TYPE.var(), false, node),
        i64::from(device_type)
    );
    assert_eq!(
        eds.value(od::PRODUCER_HEARTBEAT_TIME.var(), false, node),
        i64::from(c.heartbeat.period_ms)
    );
    assert_eq!(
        eds.value(od::COB_ID_SYNC.var(), false, node),
        i64::from(c.sync.cob_id.raw())
    );
    assert_eq!(
        eds.value(od::COB_ID_EMCY.var(), false, node),
        i64::from(CobId::emcy(node).raw())
    );
    assert_eq!(
        eds.value(od::SDO_SERVER_PARAMETER.sub(1), true, node),
        i64::from(CobId::sdo_rx(node).raw())
    );
    assert_eq!(
        eds.value(od::SDO_SERVER_PARAMETER.sub(2), true, node),
        i64::from(CobId::sdo_tx(node).raw())
    );
    assert_eq!(
        eds.value(od::IDENTITY_SERIAL, true, node),
        i64::from(node.get())
    );
}

/// Check the manufacturer strings 0x1008..=0x100A: the product name, and the versions every
/// emulated device reports.
fn check_strings(eds: &Eds, name: &str) {
    assert_eq!(
        get(&eds.ini, "DeviceInfo", "ProductName"),
        name,
        "{}",
        eds.name
    );
    for (index, text) in [
        (od::DEVICE_NAME, name),
        (od::HARDWARE_VERSION, devices::HARDWARE_VERSION),
        (od::SOFTWARE_VERSION, devices::SOFTWARE_VERSION),
    ] {
        let section = section_name(index.var(), false);
        assert_eq!(
            get(&eds.ini, &section, "DefaultValue"),
            text,
            "{}: [{section}]",
            eds.name
        );
        assert!(text.len() > 4, "{text:?} needs a segmented upload");
    }
}

#[test]
fn drive_eds_agrees_with_the_catalogue() {
    let eds = Eds::load("drive.eds");
    let c = Catalogue::default();
    let node = c.nodes.drive;
    let n = check_entries(&eds, devices::DRIVE, devices::DRIVE_COMPOUNDS_TABLE);
    assert_eq!(n, devices::DRIVE.len());
    check_communication_defaults(&eds, &c, node, 0x0002_0192);
    assert_eq!(parse_int(get(&eds.ini, "DeviceInfo", "NrOfRXPDO")), 1);
    assert_eq!(parse_int(get(&eds.ini, "DeviceInfo", "NrOfTXPDO")), 2);
    // The drive ships with RPDO deadline monitoring off, as real drives do: the master writes
    // the catalogue's deadline at boot.
    let factory_rpdo1 = protocol::catalogue::PdoSettings {
        event_timer_ms: 0,
        ..c.drive_rpdo1
    };
    check_pdo(
        &eds,
        node,
        od::RPDO1_COMMUNICATION,
        od::RPDO1_MAPPING,
        &factory_rpdo1,
        c.drive_rpdo1_cob_id(),
        false,
    );
    check_pdo(
        &eds,
        node,
        od::TPDO1_COMMUNICATION,
        od::TPDO1_MAPPING,
        &c.drive_tpdo1,
        c.drive_tpdo1_cob_id(),
        true,
    );
    check_pdo(
        &eds,
        node,
        od::TPDO2_COMMUNICATION,
        od::TPDO2_MAPPING,
        &c.drive_tpdo2,
        c.drive_tpdo2_cob_id(),
        true,
    );
    // No heartbeat consumer at power-on: the master enters itself in 0x1016 at boot.
    for sub in [1, 2] {
        assert_eq!(
            eds.value(od::CONSUMER_HEARTBEAT_TIME.sub(sub), true, node),
            0
        );
    }
    check_strings(&eds, devices::DRIVE_NAME);
    assert_eq!(
        eds.value(od::SUPPORTED_DRIVE_MODES.var(), false, node),
        i64::from(protocol::cia402::SupportedDriveModes::CART_DRIVE.0)
    );
    assert_eq!(
        eds.value(od::MODES_OF_OPERATION.var(), false, node),
        i64::from(i8::from(
            protocol::cia402::ModeOfOperation::CyclicSynchronousVelocity
        ))
    );
    assert_eq!(
        eds.value(od::QUICK_STOP_OPTION_CODE.var(), false, node),
        i64::from(i16::from(protocol::cia402::QuickStopOption::default()))
    );
}

#[test]
fn encoder_eds_files_agree_with_the_catalogue() {
    let c = Catalogue::default();
    for (file, table, node, settings, cob, device_type, resolution) in [
        (
            "encoder.eds",
            devices::ROTARY_ENCODER,
            c.nodes.pendulum_encoder,
            c.pendulum_encoder_tpdo1,
            c.pendulum_encoder_tpdo1_cob_id(),
            protocol::cia406::PENDULUM_ENCODER_DEVICE_TYPE,
            match c.scaling.pendulum_encoder {
                protocol::catalogue::EncoderScaling::Rotary {
                    counts_per_revolution,
                } => i64::from(counts_per_revolution),
                other => panic!("pendulum encoder scaling {other:?}"),
            },
        ),
        (
            "linear-encoder.eds",
            devices::LINEAR_ENCODER,
            c.nodes.cart_encoder,
            c.cart_encoder_tpdo1,
            c.cart_encoder_tpdo1_cob_id(),
            protocol::cia406::CART_ENCODER_DEVICE_TYPE,
            match c.scaling.cart_encoder {
                protocol::catalogue::EncoderScaling::Linear { metres_per_count } => {
                    (metres_per_count * 1e9).round() as i64
                }
                other => panic!("cart encoder scaling {other:?}"),
            },
        ),
    ] {
        let eds = Eds::load(file);
        let n = check_entries(&eds, table, devices::ENCODER_COMPOUNDS_TABLE);
        assert_eq!(n, table.len());
        check_communication_defaults(&eds, &c, node, device_type);
        check_pdo(
            &eds,
            node,
            od::TPDO1_COMMUNICATION,
            od::TPDO1_MAPPING,
            &settings,
            cob,
            true,
        );
        assert_eq!(
            eds.value(od::MEASURING_UNITS_PER_REVOLUTION.var(), false, node),
            resolution,
            "{file}: 0x6001"
        );
        let name = if file == "encoder.eds" {
            devices::ROTARY_ENCODER_NAME
        } else {
            devices::LINEAR_ENCODER_NAME
        };
        check_strings(&eds, name);
        assert_eq!(parse_int(get(&eds.ini, "DeviceInfo", "NrOfRXPDO")), 0);
        assert_eq!(parse_int(get(&eds.ini, "DeviceInfo", "NrOfTXPDO")), 1);
    }
}

#[test]
fn ini_reader_rejects_what_it_should() {
    let dup = std::panic::catch_unwind(|| parse_ini("[a]\nx=1\nx=2\n"));
    assert!(dup.is_err());
    let ini = parse_ini("; comment\n[A]\nKey = 0x10\n");
    assert_eq!(parse_int(get(&ini, "a", "KEY")), 16);
    assert_eq!(
        default_value("$NODEID+0x180", NodeId::new(3).unwrap()),
        0x183
    );
    assert_eq!(default_value("$NODEID", NodeId::new(3).unwrap()), 3);
    assert_eq!(default_value("-1", NodeId::MIN), -1);
}
