//! Object dictionary addresses and the named objects of the rig (CiA 301, 402, 406, vendor).

use core::fmt;

/// A 16-bit object dictionary index.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(transparent))]
pub struct Index(pub u16);

/// One object dictionary entry: index and sub-index.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ObjectAddr {
    /// The object index.
    pub index: Index,
    /// The sub-index (0 for variables).
    pub sub: u8,
}

impl Index {
    /// Address sub-index `sub` of this object.
    pub const fn sub(self, sub: u8) -> ObjectAddr {
        ObjectAddr { index: self, sub }
    }

    /// Address the value of a variable object (sub-index 0).
    pub const fn var(self) -> ObjectAddr {
        ObjectAddr {
            index: self,
            sub: 0,
        }
    }

    /// RPDO `n` (1..=512) communication parameter, 0x1400 + n − 1.
    pub const fn rpdo_communication(n: u16) -> Option<Index> {
        pdo_index(0x1400, n)
    }

    /// RPDO `n` (1..=512) mapping parameter, 0x1600 + n − 1.
    pub const fn rpdo_mapping(n: u16) -> Option<Index> {
        pdo_index(0x1600, n)
    }

    /// TPDO `n` (1..=512) communication parameter, 0x1800 + n − 1.
    pub const fn tpdo_communication(n: u16) -> Option<Index> {
        pdo_index(0x1800, n)
    }

    /// TPDO `n` (1..=512) mapping parameter, 0x1A00 + n − 1.
    pub const fn tpdo_mapping(n: u16) -> Option<Index> {
        pdo_index(0x1A00, n)
    }

    /// True for the manufacturer-specific segment 0x2000..=0x5FFF.
    pub const fn is_manufacturer_specific(self) -> bool {
        self.0 >= 0x2000 && self.0 <= 0x5FFF
    }
}

const fn pdo_index(base: u16, n: u16) -> Option<Index> {
    if n >= 1 && n <= 512 {
        Some(Index(base + n - 1))
    } else {
        None
    }
}

impl ObjectAddr {
    /// Build an address from index and sub-index.
    pub const fn new(index: u16, sub: u8) -> ObjectAddr {
        ObjectAddr {
            index: Index(index),
            sub,
        }
    }
}

impl fmt::Display for Index {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:#06x}", self.0)
    }
}

impl fmt::Display for ObjectAddr {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:#06x}:{:02x}", self.index.0, self.sub)
    }
}

/// CiA 301 basic data types (the index of the data type definition object).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DataType {
    /// BOOLEAN, 0x0001.
    Boolean,
    /// INTEGER8, 0x0002.
    Integer8,
    /// INTEGER16, 0x0003.
    Integer16,
    /// INTEGER32, 0x0004.
    Integer32,
    /// UNSIGNED8, 0x0005.
    Unsigned8,
    /// UNSIGNED16, 0x0006.
    Unsigned16,
    /// UNSIGNED32, 0x0007.
    Unsigned32,
    /// REAL32, 0x0008.
    Real32,
    /// VISIBLE_STRING, 0x0009.
    VisibleString,
    /// OCTET_STRING, 0x000A.
    OctetString,
    /// DOMAIN, 0x000F: bytes of any length.
    Domain,
    /// Any other data type code.
    Unknown(u16),
}

impl DataType {
    /// Decode a data type code.
    pub const fn from_code(code: u16) -> DataType {
        match code {
            0x0001 => DataType::Boolean,
            0x0002 => DataType::Integer8,
            0x0003 => DataType::Integer16,
            0x0004 => DataType::Integer32,
            0x0005 => DataType::Unsigned8,
            0x0006 => DataType::Unsigned16,
            0x0007 => DataType::Unsigned32,
            0x0008 => DataType::Real32,
            0x0009 => DataType::VisibleString,
            0x000A => DataType::OctetString,
            0x000F => DataType::Domain,
            other => DataType::Unknown(other),
        }
    }

    /// Return the data type code.
    pub const fn code(self) -> u16 {
        match self {
            DataType::Boolean => 0x0001,
            DataType::Integer8 => 0x0002,
            DataType::Integer16 => 0x0003,
            DataType::Integer32 => 0x0004,
            DataType::Unsigned8 => 0x0005,
            DataType::Unsigned16 => 0x0006,
            DataType::Unsigned32 => 0x0007,
            DataType::Real32 => 0x0008,
            DataType::VisibleString => 0x0009,
            DataType::OctetString => 0x000A,
            DataType::Domain => 0x000F,
            DataType::Unknown(code) => code,
        }
    }

    /// Size in bits of a fixed-size type, `None` for strings and unknown types.
    pub const fn bits(self) -> Option<u8> {
        match self {
            DataType::Boolean => Some(1),
            DataType::Integer8 | DataType::Unsigned8 => Some(8),
            DataType::Integer16 | DataType::Unsigned16 => Some(16),
            DataType::Integer32 | DataType::Unsigned32 | DataType::Real32 => Some(32),
            DataType::VisibleString
            | DataType::OctetString
            | DataType::Domain
            | DataType::Unknown(_) => None,
        }
    }

    /// True for the types whose value is a run of bytes (strings and domains).
    pub const fn is_bytes(self) -> bool {
        matches!(
            self,
            DataType::VisibleString | DataType::OctetString | DataType::Domain
        )
    }

    /// True for the signed integer types (whose PDO values need sign extension).
    pub const fn is_signed(self) -> bool {
        matches!(
            self,
            DataType::Integer8 | DataType::Integer16 | DataType::Integer32
        )
    }
}

/// Who may read or write an object over SDO.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Access {
    /// Read only (`ro`).
    ReadOnly,
    /// Write only (`wo`).
    WriteOnly,
    /// Read and write (`rw`).
    ReadWrite,
    /// Constant (`const`).
    Const,
}

impl Access {
    /// True if an SDO upload may read the object.
    pub const fn readable(self) -> bool {
        !matches!(self, Access::WriteOnly)
    }

    /// True if an SDO download may write the object.
    pub const fn writable(self) -> bool {
        matches!(self, Access::WriteOnly | Access::ReadWrite)
    }

    /// The CiA 306 (EDS) spelling: `ro`, `wo`, `rw`, `const`.
    pub const fn eds_name(self) -> &'static str {
        match self {
            Access::ReadOnly => "ro",
            Access::WriteOnly => "wo",
            Access::ReadWrite => "rw",
            Access::Const => "const",
        }
    }
}

// --- CiA 301 communication profile -------------------------------------------------------------

/// 0x1000 device type (u32: profile number in the low 16 bits).
pub const DEVICE_TYPE: Index = Index(0x1000);
/// 0x1001 error register (u8).
pub const ERROR_REGISTER: Index = Index(0x1001);
/// 0x1005 COB-ID SYNC message (u32).
pub const COB_ID_SYNC: Index = Index(0x1005);
/// 0x1006 communication cycle period (u32, µs).
pub const COMMUNICATION_CYCLE_PERIOD: Index = Index(0x1006);
/// 0x1014 COB-ID EMCY (u32).
pub const COB_ID_EMCY: Index = Index(0x1014);
/// 0x1016 consumer heartbeat time (array of u32: node << 16 | time ms).
pub const CONSUMER_HEARTBEAT_TIME: Index = Index(0x1016);
/// 0x1017 producer heartbeat time (u16, ms).
pub const PRODUCER_HEARTBEAT_TIME: Index = Index(0x1017);
/// 0x1008 manufacturer device name (VISIBLE_STRING).
pub const DEVICE_NAME: Index = Index(0x1008);
/// 0x1009 manufacturer hardware version (VISIBLE_STRING).
pub const HARDWARE_VERSION: Index = Index(0x1009);
/// 0x100A manufacturer software version (VISIBLE_STRING).
pub const SOFTWARE_VERSION: Index = Index(0x100A);
/// 0x1018 identity object (record: vendor ID, product code, revision, serial number).
pub const IDENTITY: Index = Index(0x1018);
/// 0x1200 SDO server parameter (record: sub 1 COB-ID client → server, sub 2 server → client).
pub const SDO_SERVER_PARAMETER: Index = Index(0x1200);
/// 0x1019 synchronous counter overflow value (u8).
pub const SYNC_COUNTER_OVERFLOW: Index = Index(0x1019);

/// 0x1018 sub 1 vendor ID (u32).
pub const IDENTITY_VENDOR_ID: ObjectAddr = IDENTITY.sub(1);
/// 0x1018 sub 2 product code (u32).
pub const IDENTITY_PRODUCT_CODE: ObjectAddr = IDENTITY.sub(2);
/// 0x1018 sub 3 revision number (u32).
pub const IDENTITY_REVISION: ObjectAddr = IDENTITY.sub(3);
/// 0x1018 sub 4 serial number (u32).
pub const IDENTITY_SERIAL: ObjectAddr = IDENTITY.sub(4);

/// 0x1400 RPDO1 communication parameter.
pub const RPDO1_COMMUNICATION: Index = Index(0x1400);
/// 0x1600 RPDO1 mapping parameter.
pub const RPDO1_MAPPING: Index = Index(0x1600);
/// 0x1800 TPDO1 communication parameter.
pub const TPDO1_COMMUNICATION: Index = Index(0x1800);
/// 0x1801 TPDO2 communication parameter.
pub const TPDO2_COMMUNICATION: Index = Index(0x1801);
/// 0x1A00 TPDO1 mapping parameter.
pub const TPDO1_MAPPING: Index = Index(0x1A00);
/// 0x1A01 TPDO2 mapping parameter.
pub const TPDO2_MAPPING: Index = Index(0x1A01);

/// Sub-indices of a PDO communication parameter record (0x1400.., 0x1800..).
pub mod pdo_communication {
    /// Highest sub-index supported (u8).
    pub const COUNT: u8 = 0;
    /// COB-ID used by the PDO (u32, bit 31 = not valid).
    pub const COB_ID: u8 = 1;
    /// Transmission type (u8).
    pub const TRANSMISSION_TYPE: u8 = 2;
    /// Inhibit time (u16, multiples of 100 µs).
    pub const INHIBIT_TIME: u8 = 3;
    /// Event timer (u16, ms); for an RPDO the deadline-monitoring timeout.
    pub const EVENT_TIMER: u8 = 5;
    /// SYNC start value (u8).
    pub const SYNC_START: u8 = 6;
}

/// 0x1400 sub 5: RPDO1 event timer, the drive's command deadline (u16, ms).
pub const RPDO1_EVENT_TIMER: ObjectAddr = RPDO1_COMMUNICATION.sub(pdo_communication::EVENT_TIMER);

// --- CiA 402 drives and motion control ---------------------------------------------------------

/// 0x603F error code (u16, the last EMCY error code).
pub const ERROR_CODE: Index = Index(0x603F);
/// 0x6040 controlword (u16).
pub const CONTROLWORD: Index = Index(0x6040);
/// 0x6041 statusword (u16).
pub const STATUSWORD: Index = Index(0x6041);
/// 0x605A quick stop option code (i16).
pub const QUICK_STOP_OPTION_CODE: Index = Index(0x605A);
/// 0x6060 modes of operation (i8).
pub const MODES_OF_OPERATION: Index = Index(0x6060);
/// 0x6061 modes of operation display (i8).
pub const MODES_OF_OPERATION_DISPLAY: Index = Index(0x6061);
/// 0x6064 position actual value (i32, position units: µm for the cart).
pub const POSITION_ACTUAL: Index = Index(0x6064);
/// 0x606C velocity actual value (i32, velocity units: µm/s for the cart).
pub const VELOCITY_ACTUAL: Index = Index(0x606C);
/// 0x607F max profile velocity (u32, velocity units).
pub const MAX_PROFILE_VELOCITY: Index = Index(0x607F);
/// 0x6083 profile acceleration (u32, acceleration units: µm/s²).
pub const PROFILE_ACCELERATION: Index = Index(0x6083);
/// 0x6084 profile deceleration (u32, acceleration units).
pub const PROFILE_DECELERATION: Index = Index(0x6084);
/// 0x6085 quick stop deceleration (u32, acceleration units).
pub const QUICK_STOP_DECELERATION: Index = Index(0x6085);
/// 0x60FF target velocity (i32, velocity units).
pub const TARGET_VELOCITY: Index = Index(0x60FF);
/// 0x6502 supported drive modes (u32 bit set).
pub const SUPPORTED_DRIVE_MODES: Index = Index(0x6502);

// --- CiA 406 encoders ---------------------------------------------------------------------------

/// 0x6000 operating parameters (u16 bit set).
pub const OPERATING_PARAMETERS: Index = Index(0x6000);
/// 0x6001 measuring units per revolution (u32).
pub const MEASURING_UNITS_PER_REVOLUTION: Index = Index(0x6001);
/// 0x6002 total measuring range in measuring units (u32).
pub const TOTAL_MEASURING_RANGE: Index = Index(0x6002);
/// 0x6003 preset value (u32).
pub const PRESET_VALUE: Index = Index(0x6003);
/// 0x6004 position value (u32 rotary, i32 linear on this rig).
pub const POSITION_VALUE: Index = Index(0x6004);
/// 0x6200 cyclic timer (u16, ms; 0 = send on SYNC only).
pub const CYCLIC_TIMER: Index = Index(0x6200);

// --- Manufacturer-specific objects of the rig's emulated drive ---------------------------------

/// 0x2000 servo time constant T (f32, s).
pub const SERVO_TIME_CONSTANT: Index = Index(0x2000);
/// 0x2001 servo velocity gain K (f32, dimensionless: velocity per commanded velocity).
pub const SERVO_VELOCITY_GAIN: Index = Index(0x2001);
/// 0x2002 velocity bias (i32, µm/s).
pub const VELOCITY_BIAS: Index = Index(0x2002);
/// 0x2010 target voltage (i32, mV) for the vendor voltage mode of the rotary plant.
pub const TARGET_VOLTAGE: Index = Index(0x2010);
/// 0x2011 voltage actual (i32, mV).
pub const VOLTAGE_ACTUAL: Index = Index(0x2011);

#[cfg(test)]
mod test {
    use super::*;

    #[test]
    fn pdo_parameter_indices() {
        assert_eq!(Index::rpdo_communication(1), Some(RPDO1_COMMUNICATION));
        assert_eq!(Index::rpdo_mapping(1), Some(RPDO1_MAPPING));
        assert_eq!(Index::tpdo_communication(2), Some(TPDO2_COMMUNICATION));
        assert_eq!(Index::tpdo_mapping(2), Some(TPDO2_MAPPING));
        assert_eq!(Index::tpdo_mapping(512), Some(Index(0x1BFF)));
        assert_eq!(Index::tpdo_mapping(0), None);
        assert_eq!(Index::rpdo_communication(513), None);
    }

    #[test]
    fn data_types_round_trip() {
        for code in 0..=0x20 {
            assert_eq!(DataType::from_code(code).code(), code);
        }
        assert_eq!(DataType::Integer32.bits(), Some(32));
        assert!(DataType::Integer16.is_signed());
        assert!(!DataType::Unsigned16.is_signed());
    }

    #[test]
    fn display() {
        extern crate std;
        use std::string::ToString;
        assert_eq!(RPDO1_EVENT_TIMER.to_string(), "0x1400:05");
        assert_eq!(TARGET_VELOCITY.to_string(), "0x60ff");
        assert!(SERVO_TIME_CONSTANT.is_manufacturer_specific());
        assert!(!TARGET_VELOCITY.is_manufacturer_specific());
    }
}
