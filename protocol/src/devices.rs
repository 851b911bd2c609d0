//! What the object dictionaries of the rig's emulated nodes hold: one row per entry, with
//! type, access and PDO mappability. The EDS files in `eds/` describe the same entries (a test
//! keeps them in step), and an emulator can check its dictionary against these tables.
//!
//! Records and arrays list sub-index 0 (the highest sub-index, `u8`, read-only) and each
//! sub-index they implement.

use crate::od::{self, Access, DataType, Index, ObjectAddr};

/// 0x1008 of the emulated drive (the `ProductName` of `eds/drive.eds`).
pub const DRIVE_NAME: &str = "pendulum-can drive emulator";
/// 0x1008 of the emulated rotary (pendulum, arm) encoder.
pub const ROTARY_ENCODER_NAME: &str = "pendulum-can rotary encoder emulator";
/// 0x1008 of the emulated linear (cart) encoder.
pub const LINEAR_ENCODER_NAME: &str = "pendulum-can linear encoder emulator";
/// 0x1009 of every emulated device (0x1018 sub 3, the revision, is 1).
pub const HARDWARE_VERSION: &str = "emulated rev 1";
/// 0x100A of every emulated device: the project and its version.
pub const SOFTWARE_VERSION: &str = concat!("pendulum-can ", env!("CARGO_PKG_VERSION"));
/// 0x1018 sub 1 of every emulated device of the rig (unregistered, vendor-specific range).
pub const VENDOR_ID: u32 = 0x0000_0E7D;

/// One object dictionary entry of a device.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ObjectDescription {
    /// Index and sub-index.
    pub addr: ObjectAddr,
    /// The EDS `ParameterName`.
    pub name: &'static str,
    /// The data type.
    pub data_type: DataType,
    /// SDO access.
    pub access: Access,
    /// True if the entry may be mapped into a PDO.
    pub pdo_mappable: bool,
}

/// A record or array object and its name (the EDS section of the whole object).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CompoundDescription {
    /// The index.
    pub index: Index,
    /// The EDS `ParameterName`.
    pub name: &'static str,
    /// True for an ARRAY (all sub-entries of one type), false for a RECORD.
    pub array: bool,
}

const fn var(
    index: Index,
    name: &'static str,
    data_type: DataType,
    access: Access,
    pdo_mappable: bool,
) -> ObjectDescription {
    ObjectDescription {
        addr: index.var(),
        name,
        data_type,
        access,
        pdo_mappable,
    }
}

const fn sub(
    index: Index,
    sub: u8,
    name: &'static str,
    data_type: DataType,
    access: Access,
) -> ObjectDescription {
    ObjectDescription {
        addr: index.sub(sub),
        name,
        data_type,
        access,
        pdo_mappable: false,
    }
}

const fn highest(index: Index) -> ObjectDescription {
    sub(
        index,
        0,
        "Highest sub-index supported",
        DataType::Unsigned8,
        Access::ReadOnly,
    )
}

use Access::{Const, ReadOnly as Ro, ReadWrite as Rw};
use DataType::{
    Integer8 as I8, Integer16 as I16, Integer32 as I32, Real32 as F32, Unsigned8 as U8,
    Unsigned16 as U16, Unsigned32 as U32,
};

macro_rules! communication_objects {
    () => {
        [
            var(od::DEVICE_TYPE, "Device type", U32, Const, false),
            var(od::ERROR_REGISTER, "Error register", U8, Ro, true),
            var(od::COB_ID_SYNC, "COB-ID SYNC message", U32, Rw, false),
            var(
                od::DEVICE_NAME,
                "Manufacturer device name",
                DataType::VisibleString,
                Const,
                false,
            ),
            var(
                od::HARDWARE_VERSION,
                "Manufacturer hardware version",
                DataType::VisibleString,
                Const,
                false,
            ),
            var(
                od::SOFTWARE_VERSION,
                "Manufacturer software version",
                DataType::VisibleString,
                Const,
                false,
            ),
            var(od::COB_ID_EMCY, "COB-ID EMCY", U32, Ro, false),
            highest(od::CONSUMER_HEARTBEAT_TIME),
            sub(
                od::CONSUMER_HEARTBEAT_TIME,
                1,
                "Consumer heartbeat time 1",
                U32,
                Rw,
            ),
            sub(
                od::CONSUMER_HEARTBEAT_TIME,
                2,
                "Consumer heartbeat time 2",
                U32,
                Rw,
            ),
            var(
                od::PRODUCER_HEARTBEAT_TIME,
                "Producer heartbeat time",
                U16,
                Rw,
                false,
            ),
            highest(od::IDENTITY),
            sub(od::IDENTITY, 1, "Vendor-ID", U32, Ro),
            sub(od::IDENTITY, 2, "Product code", U32, Ro),
            sub(od::IDENTITY, 3, "Revision number", U32, Ro),
            sub(od::IDENTITY, 4, "Serial number", U32, Ro),
            highest(od::SDO_SERVER_PARAMETER),
            sub(
                od::SDO_SERVER_PARAMETER,
                1,
                "COB-ID client to server",
                U32,
                Ro,
            ),
            sub(
                od::SDO_SERVER_PARAMETER,
                2,
                "COB-ID server to client",
                U32,
                Ro,
            ),
        ]
    };
}

macro_rules! pdo_objects {
    ($comm:expr, $map:expr, $what:literal) => {
        [
            highest($comm),
            sub($comm, 1, "COB-ID used by PDO", U32, Rw),
            sub($comm, 2, "Transmission type", U8, Rw),
            sub($comm, 5, "Event timer", U16, Rw),
            sub($map, 0, "Number of mapped objects", U8, Rw),
            sub($map, 1, concat!($what, " mapping entry 1"), U32, Rw),
            sub($map, 2, concat!($what, " mapping entry 2"), U32, Rw),
            sub($map, 3, concat!($what, " mapping entry 3"), U32, Rw),
            sub($map, 4, concat!($what, " mapping entry 4"), U32, Rw),
            sub($map, 5, concat!($what, " mapping entry 5"), U32, Rw),
            sub($map, 6, concat!($what, " mapping entry 6"), U32, Rw),
            sub($map, 7, concat!($what, " mapping entry 7"), U32, Rw),
            sub($map, 8, concat!($what, " mapping entry 8"), U32, Rw),
        ]
    };
}

const COMMUNICATION: [ObjectDescription; 19] = communication_objects!();
const RPDO1: [ObjectDescription; 13] =
    pdo_objects!(od::RPDO1_COMMUNICATION, od::RPDO1_MAPPING, "RPDO1");
const TPDO1: [ObjectDescription; 13] =
    pdo_objects!(od::TPDO1_COMMUNICATION, od::TPDO1_MAPPING, "TPDO1");
const TPDO2: [ObjectDescription; 13] =
    pdo_objects!(od::TPDO2_COMMUNICATION, od::TPDO2_MAPPING, "TPDO2");

const DRIVE_PROFILE: [ObjectDescription; 19] = [
    var(
        od::SERVO_TIME_CONSTANT,
        "Servo time constant",
        F32,
        Rw,
        false,
    ),
    var(
        od::SERVO_VELOCITY_GAIN,
        "Servo velocity gain",
        F32,
        Rw,
        false,
    ),
    var(od::VELOCITY_BIAS, "Velocity bias", I32, Rw, false),
    var(od::TARGET_VOLTAGE, "Target voltage", I32, Rw, true),
    var(od::VOLTAGE_ACTUAL, "Voltage actual value", I32, Ro, true),
    var(od::ERROR_CODE, "Error code", U16, Ro, true),
    var(od::CONTROLWORD, "Controlword", U16, Rw, true),
    var(od::STATUSWORD, "Statusword", U16, Ro, true),
    var(
        od::QUICK_STOP_OPTION_CODE,
        "Quick stop option code",
        I16,
        Rw,
        false,
    ),
    var(od::MODES_OF_OPERATION, "Modes of operation", I8, Rw, true),
    var(
        od::MODES_OF_OPERATION_DISPLAY,
        "Modes of operation display",
        I8,
        Ro,
        true,
    ),
    var(od::POSITION_ACTUAL, "Position actual value", I32, Ro, true),
    var(od::VELOCITY_ACTUAL, "Velocity actual value", I32, Ro, true),
    var(
        od::MAX_PROFILE_VELOCITY,
        "Max profile velocity",
        U32,
        Rw,
        false,
    ),
    var(
        od::PROFILE_ACCELERATION,
        "Profile acceleration",
        U32,
        Rw,
        false,
    ),
    var(
        od::PROFILE_DECELERATION,
        "Profile deceleration",
        U32,
        Rw,
        false,
    ),
    var(
        od::QUICK_STOP_DECELERATION,
        "Quick stop deceleration",
        U32,
        Rw,
        false,
    ),
    var(od::TARGET_VELOCITY, "Target velocity", I32, Rw, true),
    var(
        od::SUPPORTED_DRIVE_MODES,
        "Supported drive modes",
        U32,
        Ro,
        false,
    ),
];

const ENCODER_PROFILE_ROTARY: [ObjectDescription; 6] = [
    var(
        od::OPERATING_PARAMETERS,
        "Operating parameters",
        U16,
        Rw,
        false,
    ),
    var(
        od::MEASURING_UNITS_PER_REVOLUTION,
        "Measuring units per revolution",
        U32,
        Ro,
        false,
    ),
    var(
        od::TOTAL_MEASURING_RANGE,
        "Total measuring range in measuring units",
        U32,
        Ro,
        false,
    ),
    var(od::PRESET_VALUE, "Preset value", U32, Rw, false),
    var(od::POSITION_VALUE, "Position value", U32, Ro, true),
    var(od::CYCLIC_TIMER, "Cyclic timer", U16, Rw, false),
];

const ENCODER_PROFILE_LINEAR: [ObjectDescription; 6] = [
    ENCODER_PROFILE_ROTARY[0],
    var(
        od::MEASURING_UNITS_PER_REVOLUTION,
        "Measuring step",
        U32,
        Ro,
        false,
    ),
    ENCODER_PROFILE_ROTARY[2],
    var(od::PRESET_VALUE, "Preset value", I32, Rw, false),
    var(od::POSITION_VALUE, "Position value", I32, Ro, true),
    ENCODER_PROFILE_ROTARY[5],
];

const fn concat<const N: usize>(parts: &[&[ObjectDescription]]) -> [ObjectDescription; N] {
    let mut out = [COMMUNICATION[0]; N];
    let mut n = 0;
    let mut p = 0;
    while p < parts.len() {
        let mut i = 0;
        while i < parts[p].len() {
            out[n] = parts[p][i];
            n += 1;
            i += 1;
        }
        p += 1;
    }
    assert!(n == N, "object table length");
    out
}

const DRIVE_LEN: usize = 19 + 13 * 3 + 19;
const DRIVE_TABLE: [ObjectDescription; DRIVE_LEN] =
    concat(&[&COMMUNICATION, &RPDO1, &TPDO1, &TPDO2, &DRIVE_PROFILE]);

const ENCODER_LEN: usize = 19 + 13 + 6;
const ROTARY_TABLE: [ObjectDescription; ENCODER_LEN] =
    concat(&[&COMMUNICATION, &TPDO1, &ENCODER_PROFILE_ROTARY]);
const LINEAR_TABLE: [ObjectDescription; ENCODER_LEN] =
    concat(&[&COMMUNICATION, &TPDO1, &ENCODER_PROFILE_LINEAR]);

/// The entries of the emulated CiA 402 drive (node 1, `eds/drive.eds`).
pub const DRIVE: &[ObjectDescription] = &DRIVE_TABLE;
/// The entries of the emulated rotary encoder (pendulum, node 3, `eds/encoder.eds`).
pub const ROTARY_ENCODER: &[ObjectDescription] = &ROTARY_TABLE;
/// The entries of the emulated linear encoder (cart, node 2, `eds/linear-encoder.eds`).
///
/// Rig convention: 0x6001 holds the measuring step in nm, and 0x6002 is 0 (no wrap).
pub const LINEAR_ENCODER: &[ObjectDescription] = &LINEAR_TABLE;

const COMPOUNDS_COMMON: [CompoundDescription; 5] = [
    CompoundDescription {
        index: od::CONSUMER_HEARTBEAT_TIME,
        name: "Consumer heartbeat time",
        array: true,
    },
    CompoundDescription {
        index: od::IDENTITY,
        name: "Identity object",
        array: false,
    },
    CompoundDescription {
        index: od::SDO_SERVER_PARAMETER,
        name: "SDO server parameter",
        array: false,
    },
    CompoundDescription {
        index: od::TPDO1_COMMUNICATION,
        name: "TPDO1 communication parameter",
        array: false,
    },
    CompoundDescription {
        index: od::TPDO1_MAPPING,
        name: "TPDO1 mapping parameter",
        array: false,
    },
];

const DRIVE_COMPOUNDS: [CompoundDescription; 9] = [
    COMPOUNDS_COMMON[0],
    COMPOUNDS_COMMON[1],
    COMPOUNDS_COMMON[2],
    CompoundDescription {
        index: od::RPDO1_COMMUNICATION,
        name: "RPDO1 communication parameter",
        array: false,
    },
    CompoundDescription {
        index: od::RPDO1_MAPPING,
        name: "RPDO1 mapping parameter",
        array: false,
    },
    COMPOUNDS_COMMON[3],
    CompoundDescription {
        index: od::TPDO2_COMMUNICATION,
        name: "TPDO2 communication parameter",
        array: false,
    },
    COMPOUNDS_COMMON[4],
    CompoundDescription {
        index: od::TPDO2_MAPPING,
        name: "TPDO2 mapping parameter",
        array: false,
    },
];

/// The records and arrays of the drive.
pub const DRIVE_COMPOUNDS_TABLE: &[CompoundDescription] = &DRIVE_COMPOUNDS;
/// The records and arrays of either encoder.
pub const ENCODER_COMPOUNDS_TABLE: &[CompoundDescription] = &COMPOUNDS_COMMON;

/// Return the description of `addr` in `table`.
pub fn find(table: &[ObjectDescription], addr: ObjectAddr) -> Option<&ObjectDescription> {
    table.iter().find(|d| d.addr == addr)
}

#[cfg(test)]
mod test {
    use super::*;

    #[test]
    fn tables_have_unique_entries_and_sub_zero() {
        for table in [DRIVE, ROTARY_ENCODER, LINEAR_ENCODER] {
            for (i, d) in table.iter().enumerate() {
                assert!(!d.name.is_empty(), "{}", d.addr);
                assert!(
                    table[i + 1..].iter().all(|e| e.addr != d.addr),
                    "{} twice",
                    d.addr
                );
                if d.addr.sub != 0 {
                    assert!(
                        find(table, d.addr.index.var()).is_some(),
                        "{} has no sub-index 0",
                        d.addr
                    );
                }
                if d.pdo_mappable {
                    assert!(d.data_type.bits().is_some());
                }
            }
        }
        assert_eq!(DRIVE.len(), 77);
        assert!(find(DRIVE, od::SYNC_COUNTER_OVERFLOW.var()).is_none());
        assert_eq!(
            find(LINEAR_ENCODER, od::POSITION_VALUE.var()).map(|d| d.data_type),
            Some(DataType::Integer32)
        );
        assert_eq!(
            find(ROTARY_ENCODER, od::POSITION_VALUE.var()).map(|d| d.data_type),
            Some(DataType::Unsigned32)
        );
    }

    #[test]
    fn compounds_cover_every_sub_indexed_object() {
        for (table, compounds) in [
            (DRIVE, DRIVE_COMPOUNDS_TABLE),
            (ROTARY_ENCODER, ENCODER_COMPOUNDS_TABLE),
            (LINEAR_ENCODER, ENCODER_COMPOUNDS_TABLE),
        ] {
            for d in table.iter().filter(|d| d.addr.sub != 0) {
                assert!(
                    compounds.iter().any(|c| c.index == d.addr.index),
                    "{} is not in the compound table",
                    d.addr.index
                );
            }
        }
    }
}
