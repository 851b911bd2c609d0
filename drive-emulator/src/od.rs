//! The drive's object dictionary (the content of `protocol/eds/drive.eds`).
//!
//! | index | name | type | access | notes |
//! |---|---|---|---|---|
//! | 0x1000 | device type | u32 | const | 0x0002_0192: CiA 402, servo drive |
//! | 0x1001 | error register | u8 | ro | |
//! | 0x1005 | COB-ID SYNC | u32 | rw | |
//! | 0x1008 / 0x1009 / 0x100A | device name / hardware / software version | string | const | |
//! | 0x1014 | COB-ID EMCY | u32 | ro | 0x080 + node |
//! | 0x1016 | consumer heartbeat time | u32 ×2 | rw | 0 at power-on: the master enters itself |
//! | 0x1017 | producer heartbeat time | u16 | rw | ms |
//! | 0x1018 | identity | record | ro | |
//! | 0x1200 | SDO server parameter | record | ro | |
//! | 0x1400 / 0x1600 | RPDO1 communication / mapping | record | rw | deadline (sub 5) 0 at power-on |
//! | 0x1800, 0x1801 / 0x1A00, 0x1A01 | TPDO1, TPDO2 | record | rw | mapping: pre-op only |
//! | 0x2000 | servo time constant T | f32 | rw | s, 1e−4..=10 |
//! | 0x2001 | servo velocity gain K | f32 | rw | true gain over nominal, 0.01..=100 |
//! | 0x2002 | velocity bias | i32 | rw | velocity units |
//! | 0x2010 | target voltage | i32 | rw, mappable | mV (vendor voltage mode −1) |
//! | 0x2011 | voltage actual | i32 | ro, mappable | mV: the voltage applied to the motor |
//! | 0x603F | error code | u16 | ro, mappable | last EMCY code |
//! | 0x6040 | controlword | u16 | rw, mappable | |
//! | 0x6041 | statusword | u16 | ro, mappable | |
//! | 0x605A | quick stop option code | i16 | rw | 0..=8, default 2 |
//! | 0x6060 | modes of operation | i8 | rw, mappable | 3, 9 (cart) or −1 (rotary) |
//! | 0x6061 | modes of operation display | i8 | ro, mappable | |
//! | 0x6064 | position actual value | i32 | ro, mappable | position units |
//! | 0x606C | velocity actual value | i32 | ro, mappable | velocity units |
//! | 0x607F | max profile velocity | u32 | rw | velocity units |
//! | 0x6083 | profile acceleration | u32 | rw | acceleration units |
//! | 0x6084 | profile deceleration | u32 | rw | acceleration units |
//! | 0x6085 | quick stop deceleration | u32 | rw | acceleration units |
//! | 0x60FF | target velocity | i32 | rw, mappable | velocity units |
//! | 0x6502 | supported drive modes | u32 | ro | |
//!
//! Units (the catalogue's scaling): the cart in µm, µm/s, µm/s²; the rotary arm in µrad,
//! µrad/s, µrad/s².
//!
//! The drive ships as real drives do: RPDO deadline monitoring and the heartbeat consumer
//! are off until a master sets them. `drive.factory` picks the PDOs it ships with: the
//! catalogue's (the table above, what `eds/drive.eds` describes), or a vendor-typical set
//! ([`rig::DriveFactory::Vendor`]: RPDO1 controlword, RPDO2 0x1401/0x1601 target, TPDO1
//! statusword on change, TPDO2 position and velocity actual on a 10 ms timer, no heartbeat).

use protocol::catalogue::Catalogue;
use protocol::catalogue::PdoSettings;
use protocol::cia402::{ModeOfOperation, QuickStopOption, SupportedDriveModes};
use protocol::id::CobId;
use protocol::od::{self, ObjectAddr};
use slave::od::{
    Dictionary, Entry, EntryInfo, MappingEntry, ObjectDictionary, OdError, Reset, Slot, Value,
};
use slave::pdo::{self, Direction, PdoParams, transmission};
use slave::{CommunicationConfig, Identity, insert_communication_objects};

/// 0x1000 of the drive: CiA 402 (0x192) with "servo drive" (0x0002) as additional information.
pub const DEVICE_TYPE: u32 = 0x0002_0192;
pub use protocol::devices::VENDOR_ID;
/// 0x1018 sub 2 of the drive.
pub const PRODUCT_CODE: u32 = 0x0000_0402;

/// Everything the dictionary's power-on values come from (node IDs, COB-IDs, mappings,
/// heartbeat and RPDO times and scaling from the configuration's catalogue).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveSetup {
    /// The message catalogue (node IDs, COB-IDs, PDO mappings, scaling).
    pub catalogue: Catalogue,
    /// The plant behind the drive is the rotary one (voltage mode) rather than the cart.
    pub rotary: bool,
    /// Mode of operation at power-on.
    pub mode: ModeOfOperation,
    /// The PDOs and heartbeat the drive has at power-on.
    pub factory: rig::DriveFactory,
    /// Producer heartbeat time at power-on, ms.
    pub heartbeat_period_ms: u16,
    /// Max profile velocity, SI (m/s or rad/s).
    pub max_velocity: f64,
    /// Profile acceleration = deceleration, SI.
    pub profile_accel: f64,
    /// Quick stop deceleration, SI.
    pub quick_stop_decel: f64,
    /// True servo time constant T, s.
    pub servo_time_constant_s: f64,
    /// True servo gain over the model's (the nominal gain the drive converts demands with).
    pub servo_gain_factor: f64,
    /// True offset of the velocity demand, m/s.
    pub velocity_bias_m_s: f64,
    /// The motor's direction against the rig's axis, ±1 (`truth.drive_direction`).
    pub direction: f64,
}

impl DriveSetup {
    /// The setup of a rig configuration: the servo objects start at the emulated truth.
    pub fn from_config(config: &rig::Config) -> DriveSetup {
        let rotary = config.plant.kind == rig::PlantKind::Rotary;
        let mode = match config.drive.mode {
            rig::DriveMode::ProfileVelocity => ModeOfOperation::ProfileVelocity,
            rig::DriveMode::CyclicSynchronousVelocity => ModeOfOperation::CyclicSynchronousVelocity,
            rig::DriveMode::Voltage => ModeOfOperation::VendorVoltage,
        };
        let catalogue = config.catalogue;
        let model = &config.plant.cart;
        let truth = config.truth.cart.apply(model);
        DriveSetup {
            catalogue,
            rotary,
            mode,
            factory: config.drive.factory,
            heartbeat_period_ms: match config.drive.factory {
                rig::DriveFactory::Catalogue => catalogue.heartbeat.period_ms,
                rig::DriveFactory::Vendor => 0,
            },
            max_velocity: if rotary {
                // The arm's speed is bounded by the motor voltage, not by the drive.
                100.0
            } else {
                config.plant.cart.velocity_limit_m_s
            },
            profile_accel: config.drive.profile_accel_m_s2,
            quick_stop_decel: config.drive.quick_stop_decel_m_s2,
            servo_time_constant_s: truth.servo_time_constant_s,
            servo_gain_factor: truth.servo_gain / model.servo_gain,
            velocity_bias_m_s: config.truth.cart.velocity_bias_m_s.unwrap_or(0.0),
            direction: f64::from(config.truth.drive_direction),
        }
    }

    /// SI position per unit of 0x6064.
    pub fn position_per_unit(&self) -> f64 {
        self.catalogue.scaling.drive_position_per_unit
    }

    /// SI velocity per unit of 0x606C, 0x60FF, 0x607F (and acceleration units per s).
    pub fn velocity_per_unit(&self) -> f64 {
        self.catalogue.scaling.drive_velocity_per_unit
    }

    /// The modes this drive supports: velocity modes for the cart, voltage for the rotary arm.
    pub fn supported_modes(&self) -> SupportedDriveModes {
        if self.rotary {
            SupportedDriveModes(0).with(ModeOfOperation::VendorVoltage)
        } else {
            SupportedDriveModes(0)
                .with(ModeOfOperation::ProfileVelocity)
                .with(ModeOfOperation::CyclicSynchronousVelocity)
        }
    }
}

/// Saturating conversion of an SI value to integer wire units.
pub fn to_units_i32(si: f64, per_unit: f64) -> i32 {
    let units = (si / per_unit).round();
    if units.is_nan() {
        0
    } else {
        units.clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32
    }
}

/// Saturating conversion of a non-negative SI value to unsigned wire units.
pub fn to_units_u32(si: f64, per_unit: f64) -> u32 {
    let units = (si / per_unit).round();
    if units.is_nan() {
        0
    } else {
        units.clamp(0.0, f64::from(u32::MAX)) as u32
    }
}

/// The PDOs the drive ships with: direction, number, communication parameters, mapping.
fn factory_pdos(setup: &DriveSetup) -> Vec<(Direction, u16, PdoParams, Vec<MappingEntry>)> {
    let c = &setup.catalogue;
    let node = c.nodes.drive;
    let params = |cob_id: CobId, transmission_type, event_timer_ms| PdoParams {
        cob_id,
        valid: true,
        transmission_type,
        event_timer_ms,
    };
    match setup.factory {
        rig::DriveFactory::Catalogue => {
            let pdo = |direction, n, settings: PdoSettings, cob_id, event_timer_ms| {
                let p = params(cob_id, settings.transmission_type, event_timer_ms);
                (direction, n, p, settings.mapping.entries().to_vec())
            };
            vec![
                // Deadline monitoring off until a master sets 0x1400:05.
                pdo(
                    Direction::Receive,
                    1,
                    c.drive_rpdo1,
                    c.drive_rpdo1_cob_id(),
                    0,
                ),
                pdo(
                    Direction::Transmit,
                    1,
                    c.drive_tpdo1,
                    c.drive_tpdo1_cob_id(),
                    c.drive_tpdo1.event_timer_ms,
                ),
                pdo(
                    Direction::Transmit,
                    2,
                    c.drive_tpdo2,
                    c.drive_tpdo2_cob_id(),
                    c.drive_tpdo2.event_timer_ms,
                ),
            ]
        }
        rig::DriveFactory::Vendor => {
            let cob = |id: Option<CobId>| id.unwrap_or(CobId::emcy(node));
            let target = if setup.rotary {
                od::TARGET_VOLTAGE
            } else {
                od::TARGET_VELOCITY
            };
            let entry = |index: od::Index, bits| MappingEntry::new(index.var(), bits);
            vec![
                (
                    Direction::Receive,
                    1,
                    params(cob(CobId::rpdo(1, node)), transmission::EVENT_PROFILE, 0),
                    vec![entry(od::CONTROLWORD, 16)],
                ),
                (
                    Direction::Receive,
                    2,
                    params(cob(CobId::rpdo(2, node)), transmission::EVENT_PROFILE, 0),
                    vec![entry(target, 32)],
                ),
                (
                    Direction::Transmit,
                    1,
                    params(cob(CobId::tpdo(1, node)), transmission::EVENT_PROFILE, 0),
                    vec![entry(od::STATUSWORD, 16)],
                ),
                (
                    Direction::Transmit,
                    2,
                    params(
                        cob(CobId::tpdo(2, node)),
                        transmission::EVENT_MANUFACTURER,
                        VENDOR_TPDO2_TIMER_MS,
                    ),
                    vec![
                        entry(od::POSITION_ACTUAL, 32),
                        entry(od::VELOCITY_ACTUAL, 32),
                    ],
                ),
            ]
        }
    }
}

/// The event timer of the vendor profile's TPDO2 (position and velocity actual), ms.
pub const VENDOR_TPDO2_TIMER_MS: u16 = 10;

/// The drive's dictionary: a table plus the checks a table cannot express.
///
/// 0x6060 accepts only the supported modes (others abort with 0x0609_0030, value range).
#[derive(Debug, Clone, PartialEq)]
pub struct DriveDictionary {
    table: Dictionary,
    supported: SupportedDriveModes,
    /// The process values the node sets after every frame, found once.
    process: [Slot; 5],
}

/// The objects [`DriveDictionary::process`] keeps slots for.
const PROCESS_VALUES: [od::Index; 5] = [
    od::STATUSWORD,
    od::MODES_OF_OPERATION_DISPLAY,
    od::POSITION_ACTUAL,
    od::VELOCITY_ACTUAL,
    od::VOLTAGE_ACTUAL,
];

impl DriveDictionary {
    /// The power-on dictionary of a drive.
    pub fn new(setup: &DriveSetup) -> DriveDictionary {
        let c = &setup.catalogue;
        let mut table = Dictionary::new();
        insert_communication_objects(
            &mut table,
            &CommunicationConfig {
                node: c.nodes.drive,
                identity: Identity {
                    device_type: DEVICE_TYPE,
                    vendor_id: VENDOR_ID,
                    product_code: PRODUCT_CODE,
                    revision: 1,
                    serial: u32::from(c.nodes.drive.get()),
                    device_name: protocol::devices::DRIVE_NAME,
                    hardware_version: protocol::devices::HARDWARE_VERSION,
                    software_version: protocol::devices::SOFTWARE_VERSION,
                },
                heartbeat_period_ms: setup.heartbeat_period_ms,
                consumers: Vec::new(),
                consumer_slots: 2,
            },
        );
        for (direction, n, params, mapping) in factory_pdos(setup) {
            pdo::insert(&mut table, direction, n, params, &mapping);
        }
        let velocity_unit = setup.velocity_per_unit();
        let supported = setup.supported_modes();
        let accel = to_units_u32(setup.profile_accel, velocity_unit);
        table
            .insert(
                od::SERVO_TIME_CONSTANT.var(),
                Entry::rw(Value::F32(setup.servo_time_constant_s as f32)).range(1e-4, 10.0),
            )
            .insert(
                od::SERVO_VELOCITY_GAIN.var(),
                Entry::rw(Value::F32(setup.servo_gain_factor as f32)).range(0.01, 100.0),
            )
            .insert(
                od::VELOCITY_BIAS.var(),
                Entry::rw(Value::I32(to_units_i32(
                    setup.velocity_bias_m_s,
                    velocity_unit,
                ))),
            )
            .insert(
                od::TARGET_VOLTAGE.var(),
                Entry::rw(Value::I32(0)).mappable(),
            )
            .insert(
                od::VOLTAGE_ACTUAL.var(),
                Entry::ro(Value::I32(0)).mappable(),
            )
            .insert(od::ERROR_CODE.var(), Entry::ro(Value::U16(0)).mappable())
            .insert(od::CONTROLWORD.var(), Entry::rw(Value::U16(0)).mappable())
            .insert(od::STATUSWORD.var(), Entry::ro(Value::U16(0)).mappable())
            .insert(
                od::QUICK_STOP_OPTION_CODE.var(),
                Entry::rw(Value::I16(i16::from(QuickStopOption::QuickStopRamp))).range(0.0, 8.0),
            )
            .insert(
                od::MODES_OF_OPERATION.var(),
                Entry::rw(Value::I8(i8::from(setup.mode))).mappable(),
            )
            .insert(
                od::MODES_OF_OPERATION_DISPLAY.var(),
                Entry::ro(Value::I8(i8::from(setup.mode))).mappable(),
            )
            .insert(
                od::POSITION_ACTUAL.var(),
                Entry::ro(Value::I32(0)).mappable(),
            )
            .insert(
                od::VELOCITY_ACTUAL.var(),
                Entry::ro(Value::I32(0)).mappable(),
            )
            .insert(
                od::MAX_PROFILE_VELOCITY.var(),
                Entry::rw(Value::U32(to_units_u32(setup.max_velocity, velocity_unit))),
            )
            .insert(od::PROFILE_ACCELERATION.var(), Entry::rw(Value::U32(accel)))
            .insert(od::PROFILE_DECELERATION.var(), Entry::rw(Value::U32(accel)))
            .insert(
                od::QUICK_STOP_DECELERATION.var(),
                Entry::rw(Value::U32(to_units_u32(
                    setup.quick_stop_decel,
                    velocity_unit,
                ))),
            )
            .insert(
                od::TARGET_VELOCITY.var(),
                Entry::rw(Value::I32(0)).mappable(),
            )
            .insert(
                od::SUPPORTED_DRIVE_MODES.var(),
                Entry::ro(Value::U32(supported.0)),
            );
        let process = PROCESS_VALUES.map(|index| table.slot(index.var()));
        DriveDictionary {
            table,
            supported,
            process,
        }
    }

    /// The table.
    pub fn table(&self) -> &Dictionary {
        &self.table
    }

    /// Set a process value from the device side (no access check; the type must match).
    pub fn set(&mut self, addr: ObjectAddr, value: Value) {
        // The addresses the node sets are all in the table with these types.
        let _ = match self.process.iter().find(|slot| slot.addr() == addr) {
            Some(&slot) => self.table.set_at(slot, value),
            None => self.table.set(addr, value),
        };
    }

    /// An integer entry.
    pub fn get_i64(&self, addr: ObjectAddr) -> Option<i64> {
        self.table.get_i64(addr)
    }

    /// A real-valued entry.
    pub fn get_f64(&self, addr: ObjectAddr) -> Option<f64> {
        self.table.get_f64(addr)
    }
}

impl ObjectDictionary for DriveDictionary {
    fn info(&self, addr: ObjectAddr) -> Result<EntryInfo, OdError> {
        self.table.info(addr)
    }

    fn read(&self, addr: ObjectAddr) -> Result<Value, OdError> {
        self.table.read(addr)
    }

    fn read_bytes(&self, addr: ObjectAddr) -> Result<&[u8], OdError> {
        self.table.read_bytes(addr)
    }

    fn write_bytes(&mut self, addr: ObjectAddr, bytes: &[u8]) -> Result<(), OdError> {
        self.table.write_bytes(addr, bytes)
    }

    fn write(&mut self, addr: ObjectAddr, value: Value) -> Result<(), OdError> {
        if addr == od::MODES_OF_OPERATION.var() {
            if let Value::I8(raw) = value {
                if !self.supported.supports(ModeOfOperation::from(raw)) {
                    return Err(OdError::ValueRange);
                }
            }
        }
        self.table.write(addr, value)
    }

    fn reset(&mut self, scope: Reset) {
        self.table.reset(scope);
    }

    fn communication_generation(&self) -> u64 {
        self.table.communication_generation()
    }
}

#[cfg(test)]
mod test {
    use super::*;

    fn cart() -> DriveDictionary {
        DriveDictionary::new(&DriveSetup::from_config(&rig::Config::default()))
    }

    #[test]
    fn power_on_values_follow_config_and_catalogue() {
        let od = cart();
        let get = |index: u16, sub: u8| od.table().get(ObjectAddr::new(index, sub));
        assert_eq!(get(0x1000, 0), Some(Value::U32(0x0002_0192)));
        assert_eq!(get(0x1017, 0), Some(Value::U16(100)));
        // Shipped as real drives are: no heartbeat consumer, no RPDO deadline.
        assert_eq!(get(0x1016, 1), Some(Value::U32(0)));
        assert_eq!(get(0x1016, 2), Some(Value::U32(0)));
        assert_eq!(get(0x1400, 1), Some(Value::U32(0x201)));
        assert_eq!(get(0x1400, 5), Some(Value::U16(0)));
        assert_eq!(
            od.table().get_bytes(ObjectAddr::new(0x1008, 0)),
            Some(&b"pendulum-can drive emulator"[..])
        );
        assert_eq!(get(0x1600, 0), Some(Value::U8(2)));
        assert_eq!(get(0x1600, 1), Some(Value::U32(0x6040_0010)));
        assert_eq!(get(0x1600, 2), Some(Value::U32(0x60FF_0020)));
        assert_eq!(get(0x1800, 2), Some(Value::U8(1)));
        assert_eq!(get(0x1A00, 2), Some(Value::U32(0x606C_0020)));
        assert_eq!(get(0x1A01, 1), Some(Value::U32(0x6064_0020)));
        assert_eq!(get(0x6060, 0), Some(Value::I8(9)));
        assert_eq!(get(0x607F, 0), Some(Value::U32(3_000_000)));
        assert_eq!(get(0x6085, 0), Some(Value::U32(20_000_000)));
        assert_eq!(get(0x6502, 0), Some(Value::U32(0x0000_0104)));
    }

    #[test]
    fn vendor_factory_mapping() {
        let mut config = rig::Config::default();
        config.drive.factory = rig::DriveFactory::Vendor;
        let od = DriveDictionary::new(&DriveSetup::from_config(&config));
        let get = |index: u16, sub: u8| od.table().get(ObjectAddr::new(index, sub));
        let record = |index: u16| -> Vec<u32> {
            (0..=8)
                .filter_map(|sub| get(index, sub).map(Value::raw))
                .collect()
        };
        // Communication: COB-ID, transmission type, event timer.
        assert_eq!(record(0x1400), [5, 0x201, 255, 0]);
        assert_eq!(record(0x1401), [5, 0x301, 255, 0]);
        assert_eq!(record(0x1800), [5, 0x4000_0181, 255, 0]);
        assert_eq!(record(0x1801), [5, 0x4000_0281, 254, 10]);
        // Mappings: count, then the entries (unused ones 0).
        assert_eq!(record(0x1600), [1, 0x6040_0010, 0, 0, 0, 0, 0, 0, 0]);
        assert_eq!(record(0x1601), [1, 0x60FF_0020, 0, 0, 0, 0, 0, 0, 0]);
        assert_eq!(record(0x1A00), [1, 0x6041_0010, 0, 0, 0, 0, 0, 0, 0]);
        assert_eq!(
            record(0x1A01),
            [2, 0x6064_0020, 0x606C_0020, 0, 0, 0, 0, 0, 0]
        );
        assert_eq!(get(0x1017, 0), Some(Value::U16(0)), "no heartbeat");
        assert_eq!(get(0x1016, 1), Some(Value::U32(0)));
    }

    #[test]
    fn rotary_drive_maps_the_voltage() {
        let mut config = rig::Config::default();
        config.plant.kind = rig::PlantKind::Rotary;
        config.drive.mode = rig::DriveMode::Voltage;
        config.apply_plant_defaults();
        config.apply_plant_defaults();
        let od = DriveDictionary::new(&DriveSetup::from_config(&config));
        assert_eq!(
            od.table().get(ObjectAddr::new(0x1600, 2)),
            Some(Value::U32(0x2010_0020))
        );
        assert_eq!(
            od.table().get(ObjectAddr::new(0x6060, 0)),
            Some(Value::I8(-1))
        );
        assert_eq!(
            od.table().get(ObjectAddr::new(0x6502, 0)),
            Some(Value::U32(1 << 16))
        );
    }

    #[test]
    fn unsupported_modes_are_refused() {
        let mut od = cart();
        let mode = od::MODES_OF_OPERATION.var();
        assert_eq!(od.write(mode, Value::I8(3)), Ok(()));
        assert_eq!(od.write(mode, Value::I8(1)), Err(OdError::ValueRange));
        assert_eq!(od.write(mode, Value::I8(-1)), Err(OdError::ValueRange));
        assert_eq!(od.write(mode, Value::U8(3)), Err(OdError::DataType));
        assert_eq!(od.table().get(mode), Some(Value::I8(3)));
    }

    #[test]
    fn dictionary_is_the_one_the_eds_describes() {
        // protocol::devices::DRIVE is kept in step with eds/drive.eds by the protocol crate.
        for rotary in [false, true] {
            let mut config = rig::Config::default();
            if rotary {
                config.plant.kind = rig::PlantKind::Rotary;
                config.drive.mode = rig::DriveMode::Voltage;
                config.apply_plant_defaults();
            }
            let od = DriveDictionary::new(&DriveSetup::from_config(&config));
            for d in protocol::devices::DRIVE {
                let info = od
                    .info(d.addr)
                    .unwrap_or_else(|e| panic!("{} ({}) missing: {e}", d.addr, d.name));
                assert_eq!(info.data_type, d.data_type, "{} type", d.addr);
                assert_eq!(info.access, d.access, "{} access", d.addr);
                assert_eq!(info.pdo_mappable, d.pdo_mappable, "{} mappable", d.addr);
            }
            for (addr, _) in od.table().entries() {
                assert!(
                    protocol::devices::find(protocol::devices::DRIVE, addr).is_some(),
                    "{addr} is not in the EDS"
                );
            }
        }
    }

    #[test]
    fn unit_conversions_saturate() {
        assert_eq!(to_units_i32(0.1234564, 1e-6), 123_456);
        assert_eq!(to_units_i32(-1e9, 1e-6), i32::MIN);
        assert_eq!(to_units_i32(f64::NAN, 1e-6), 0);
        assert_eq!(to_units_u32(-1.0, 1e-6), 0);
        assert_eq!(to_units_u32(1e9, 1e-6), u32::MAX);
    }
}
