//! What an object dictionary entry is called and what type its value has, for the SDO
//! transfers the decoder reads: from a node's device description when one is given, else
//! from the rig's own device tables for the catalogue's nodes, else from the CiA 301
//! communication objects every device has.

use std::collections::HashMap;

use protocol::catalogue::{Catalogue, EncoderScaling};
use protocol::devices::{self, CompoundDescription, ObjectDescription};
use protocol::od::{self, DataType, ObjectAddr};

/// The type a value is shown in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ValueType {
    /// BOOLEAN.
    Boolean,
    /// A signed integer of this many bits.
    Signed(u8),
    /// An unsigned integer of this many bits.
    Unsigned(u8),
    /// REAL32.
    Real32,
    /// REAL64.
    Real64,
    /// VISIBLE_STRING (and UNICODE_STRING, shown as its bytes allow).
    Text,
    /// OCTET_STRING, DOMAIN and anything else: raw bytes.
    Bytes,
}

impl ValueType {
    fn from_od(data_type: DataType) -> ValueType {
        match data_type {
            DataType::Boolean => ValueType::Boolean,
            DataType::Integer8 => ValueType::Signed(8),
            DataType::Integer16 => ValueType::Signed(16),
            DataType::Integer32 => ValueType::Signed(32),
            DataType::Unsigned8 => ValueType::Unsigned(8),
            DataType::Unsigned16 => ValueType::Unsigned(16),
            DataType::Unsigned32 => ValueType::Unsigned(32),
            DataType::Real32 => ValueType::Real32,
            DataType::VisibleString => ValueType::Text,
            DataType::OctetString | DataType::Domain | DataType::Unknown(_) => ValueType::Bytes,
        }
    }

    fn from_eds(data_type: eds::DataType) -> ValueType {
        use eds::DataType as D;
        match data_type {
            D::Boolean => ValueType::Boolean,
            D::Integer8 => ValueType::Signed(8),
            D::Integer16 => ValueType::Signed(16),
            D::Integer24 => ValueType::Signed(24),
            D::Integer32 => ValueType::Signed(32),
            D::Integer40 => ValueType::Signed(40),
            D::Integer48 => ValueType::Signed(48),
            D::Integer56 => ValueType::Signed(56),
            D::Integer64 => ValueType::Signed(64),
            D::Unsigned8 => ValueType::Unsigned(8),
            D::Unsigned16 => ValueType::Unsigned(16),
            D::Unsigned24 => ValueType::Unsigned(24),
            D::Unsigned32 => ValueType::Unsigned(32),
            D::Unsigned40 => ValueType::Unsigned(40),
            D::Unsigned48 => ValueType::Unsigned(48),
            D::Unsigned56 => ValueType::Unsigned(56),
            D::Unsigned64 => ValueType::Unsigned(64),
            D::Real32 => ValueType::Real32,
            D::Real64 => ValueType::Real64,
            D::VisibleString | D::UnicodeString => ValueType::Text,
            _ => ValueType::Bytes,
        }
    }
}

/// An entry's name and type.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ObjectInfo {
    /// The name, `Object: sub-entry` for a sub-index of a record or array.
    pub name: String,
    /// The value's type.
    pub value_type: ValueType,
}

/// CiA 301 objects every device may have that the rig's tables leave out.
const COMMON: [(u16, u8, &str, DataType); 12] = [
    (
        0x1002,
        0,
        "Manufacturer status register",
        DataType::Unsigned32,
    ),
    (
        0x1003,
        0,
        "Pre-defined error field: number of errors",
        DataType::Unsigned8,
    ),
    (
        0x1008,
        0,
        "Manufacturer device name",
        DataType::VisibleString,
    ),
    (
        0x1009,
        0,
        "Manufacturer hardware version",
        DataType::VisibleString,
    ),
    (
        0x100A,
        0,
        "Manufacturer software version",
        DataType::VisibleString,
    ),
    (0x100C, 0, "Guard time", DataType::Unsigned16),
    (0x100D, 0, "Life time factor", DataType::Unsigned8),
    (0x1010, 1, "Store parameters: all", DataType::Unsigned32),
    (
        0x1011,
        1,
        "Restore default parameters: all",
        DataType::Unsigned32,
    ),
    (
        0x1019,
        0,
        "Synchronous counter overflow value",
        DataType::Unsigned8,
    ),
    (
        0x1029,
        1,
        "Error behaviour: communication error",
        DataType::Unsigned8,
    ),
    (0x1F80, 0, "NMT startup", DataType::Unsigned32),
];

/// Names and types of the entries of every node.
#[derive(Debug, Clone, Default)]
pub struct Dictionaries {
    /// Device descriptions given per node.
    descriptions: HashMap<u8, eds::Eds>,
    /// The rig's table per catalogue node.
    rig: HashMap<u8, (&'static [ObjectDescription], &'static [CompoundDescription])>,
}

impl Dictionaries {
    /// The rig's tables for the catalogue's nodes, and no device descriptions.
    pub fn new(catalogue: &Catalogue) -> Self {
        let encoder = |scaling: EncoderScaling| match scaling {
            EncoderScaling::Linear { .. } => devices::LINEAR_ENCODER,
            EncoderScaling::Rotary { .. } => devices::ROTARY_ENCODER,
        };
        let nodes = catalogue.nodes;
        let mut rig = HashMap::new();
        rig.insert(
            nodes.drive.get(),
            (devices::DRIVE, devices::DRIVE_COMPOUNDS_TABLE),
        );
        rig.insert(
            nodes.cart_encoder.get(),
            (
                encoder(catalogue.scaling.cart_encoder),
                devices::ENCODER_COMPOUNDS_TABLE,
            ),
        );
        rig.insert(
            nodes.pendulum_encoder.get(),
            (
                encoder(catalogue.scaling.pendulum_encoder),
                devices::ENCODER_COMPOUNDS_TABLE,
            ),
        );
        Dictionaries {
            descriptions: HashMap::new(),
            rig,
        }
    }

    /// Use `description` for `node` (it takes precedence over the rig's tables).
    pub fn add_description(&mut self, node: u8, description: eds::Eds) {
        self.descriptions.insert(node, description);
    }

    /// The name and type of `addr` on `node`, if anything describes it.
    pub fn lookup(&self, node: u8, addr: ObjectAddr) -> Option<ObjectInfo> {
        let (index, sub) = (addr.index.0, addr.sub);
        if let Some(description) = self.descriptions.get(&node) {
            if let (Some(object), Some(entry)) =
                (description.object(index), description.entry(index, sub))
            {
                let name =
                    if object.object_type == eds::ObjectType::Var || object.name == entry.name {
                        entry.name.clone()
                    } else {
                        format!("{}: {}", object.name, entry.name)
                    };
                return Some(ObjectInfo {
                    name,
                    value_type: ValueType::from_eds(entry.data_type),
                });
            }
        }
        let (table, compounds) = match self.rig.get(&node) {
            Some(&tables) => tables,
            // Another node: only the communication objects are common to all devices.
            None if index < 0x2000 => (devices::DRIVE, devices::DRIVE_COMPOUNDS_TABLE),
            None => return None,
        };
        if let Some(description) = devices::find(table, addr) {
            let compound = compounds.iter().find(|c| c.index == addr.index);
            let name = match compound {
                Some(c) => format!("{}: {}", c.name, description.name),
                None => description.name.to_owned(),
            };
            return Some(ObjectInfo {
                name,
                value_type: ValueType::from_od(description.data_type),
            });
        }
        pdo_parameter(addr).or_else(|| {
            COMMON
                .iter()
                .find(|(i, s, ..)| *i == index && *s == sub)
                .map(|&(_, _, name, data_type)| ObjectInfo {
                    name: name.to_owned(),
                    value_type: ValueType::from_od(data_type),
                })
        })
    }
}

/// The PDO communication and mapping parameters 0x1400..=0x1BFF of any PDO number.
fn pdo_parameter(addr: ObjectAddr) -> Option<ObjectInfo> {
    let index = addr.index.0;
    let (what, base) = match index {
        0x1400..=0x15FF => ("RPDO", 0x1400),
        0x1600..=0x17FF => ("RPDO", 0x1600),
        0x1800..=0x19FF => ("TPDO", 0x1800),
        0x1A00..=0x1BFF => ("TPDO", 0x1A00),
        _ => return None,
    };
    let number = index - base + 1;
    let mapping = base == 0x1600 || base == 0x1A00;
    let (entry, value_type) = if mapping {
        match addr.sub {
            0 => (
                "Number of mapped objects".to_owned(),
                ValueType::Unsigned(8),
            ),
            n => (format!("mapping entry {n}"), ValueType::Unsigned(32)),
        }
    } else {
        use od::pdo_communication as c;
        let (name, bits) = match addr.sub {
            c::COUNT => ("Highest sub-index supported", 8),
            c::COB_ID => ("COB-ID used by PDO", 32),
            c::TRANSMISSION_TYPE => ("Transmission type", 8),
            c::INHIBIT_TIME => ("Inhibit time", 16),
            c::EVENT_TIMER => ("Event timer", 16),
            c::SYNC_START => ("SYNC start value", 8),
            _ => return None,
        };
        (name.to_owned(), ValueType::Unsigned(bits))
    };
    let kind = if mapping { "mapping" } else { "communication" };
    Some(ObjectInfo {
        name: format!("{what}{number} {kind} parameter: {entry}"),
        value_type,
    })
}

#[cfg(test)]
mod test {
    use super::*;

    #[test]
    fn rig_tables_then_common_objects() {
        let d = Dictionaries::new(&Catalogue::default());
        let info = d.lookup(1, od::MODES_OF_OPERATION.var()).unwrap();
        assert_eq!(info.name, "Modes of operation");
        assert_eq!(info.value_type, ValueType::Signed(8));
        let info = d.lookup(1, od::IDENTITY_VENDOR_ID).unwrap();
        assert_eq!(info.name, "Identity object: Vendor-ID");
        // The cart encoder is linear: a signed position.
        let info = d.lookup(2, od::POSITION_VALUE.var()).unwrap();
        assert_eq!(info.value_type, ValueType::Signed(32));
        assert_eq!(
            d.lookup(3, od::POSITION_VALUE.var()).unwrap().value_type,
            ValueType::Unsigned(32)
        );
        // Another node: communication objects only.
        let info = d.lookup(10, ObjectAddr::new(0x1802, 1)).unwrap();
        assert_eq!(
            info.name,
            "TPDO3 communication parameter: COB-ID used by PDO"
        );
        let info = d.lookup(10, ObjectAddr::new(0x1A00, 0)).unwrap();
        assert_eq!(
            info.name,
            "TPDO1 mapping parameter: Number of mapped objects"
        );
        assert_eq!(
            d.lookup(10, ObjectAddr::new(0x1008, 0)).unwrap().value_type,
            ValueType::Text
        );
        assert_eq!(d.lookup(10, od::CONTROLWORD.var()), None);
    }
}
