//! Check a description against the PDO entries a controller needs from the device.

use std::fmt;

use crate::{Access, DataType, Eds};

/// Which way a PDO carries an entry, seen from the device.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Direction {
    /// The device receives the entry (mapped into one of its RPDOs).
    Rpdo,
    /// The device sends the entry (mapped into one of its TPDOs).
    Tpdo,
}

impl fmt::Display for Direction {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Direction::Rpdo => "an RPDO (received by the device)",
            Direction::Tpdo => "a TPDO (sent by the device)",
        })
    }
}

/// What the entry's type must be.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ExpectedType {
    /// Exactly this data type.
    Exact(DataType),
    /// Any fixed-size data type of this many bits.
    Bits(u8),
}

impl ExpectedType {
    fn accepts(self, found: DataType) -> bool {
        match self {
            ExpectedType::Exact(t) => t == found,
            ExpectedType::Bits(bits) => found.bits() == Some(bits),
        }
    }
}

impl fmt::Display for ExpectedType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ExpectedType::Exact(t) => write!(f, "{t}"),
            ExpectedType::Bits(bits) => write!(f, "a {bits}-bit type"),
        }
    }
}

/// One entry the controller maps into a PDO.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Expected {
    /// The object index.
    pub index: u16,
    /// The sub-index.
    pub sub: u8,
    /// The caller's name for the entry (used in messages; may be empty).
    pub name: String,
    /// The type the controller encodes.
    pub data_type: ExpectedType,
    /// Which way the PDO goes.
    pub direction: Direction,
}

impl Expected {
    /// Expect entry `index`:`sub` of type `data_type` in a PDO going `direction`.
    pub fn new(index: u16, sub: u8, data_type: ExpectedType, direction: Direction) -> Expected {
        Expected {
            index,
            sub,
            name: String::new(),
            data_type,
            direction,
        }
    }

    /// Name the entry for messages.
    pub fn named(mut self, name: impl Into<String>) -> Expected {
        self.name = name.into();
        self
    }
}

impl fmt::Display for Expected {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "0x{:04X}:{:02X}", self.index, self.sub)?;
        if !self.name.is_empty() {
            write!(f, " {}", self.name)?;
        }
        Ok(())
    }
}

/// How a description falls short of one expected entry.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Mismatch {
    /// The object or its sub-index is not in the description.
    #[error("{expected}: not in the description; expected {} mappable to {}", expected.data_type, expected.direction)]
    Missing {
        /// The entry looked for.
        expected: Expected,
    },
    /// The entry has another data type.
    #[error("{expected}: the description says {found} ({name:?}), expected {}", expected.data_type)]
    WrongType {
        /// The entry looked for.
        expected: Expected,
        /// The description's data type.
        found: DataType,
        /// The description's parameter name.
        name: String,
    },
    /// The entry has `PDOMapping=0`.
    #[error("{expected}: PDOMapping=0 ({name:?}), expected 1 to map it to {}", expected.direction)]
    NotPdoMappable {
        /// The entry looked for.
        expected: Expected,
        /// The description's parameter name.
        name: String,
    },
    /// The access type forbids the direction.
    #[error("{expected}: AccessType={access} ({name:?}) forbids mapping to {}; expected {}", expected.direction, allowed(expected.direction))]
    WrongDirection {
        /// The entry looked for.
        expected: Expected,
        /// The description's access type.
        access: Access,
        /// The description's parameter name.
        name: String,
    },
}

fn allowed(direction: Direction) -> &'static str {
    match direction {
        Direction::Rpdo => "wo, rw or rww",
        Direction::Tpdo => "ro, rw, rwr or const",
    }
}

/// Check that every expected entry exists, has the expected type and may be mapped its way.
pub fn mappable(eds: &Eds, expectations: &[Expected]) -> Result<(), Vec<Mismatch>> {
    let mut mismatches = Vec::new();
    for expected in expectations {
        let Some(entry) = eds.entry(expected.index, expected.sub) else {
            mismatches.push(Mismatch::Missing {
                expected: expected.clone(),
            });
            continue;
        };
        if !expected.data_type.accepts(entry.data_type) {
            mismatches.push(Mismatch::WrongType {
                expected: expected.clone(),
                found: entry.data_type,
                name: entry.name.clone(),
            });
        }
        if !entry.pdo_mapping {
            mismatches.push(Mismatch::NotPdoMappable {
                expected: expected.clone(),
                name: entry.name.clone(),
            });
        }
        let allowed = match expected.direction {
            Direction::Rpdo => entry.access.receivable(),
            Direction::Tpdo => entry.access.transmittable(),
        };
        if !allowed {
            mismatches.push(Mismatch::WrongDirection {
                expected: expected.clone(),
                access: entry.access,
                name: entry.name.clone(),
            });
        }
    }
    if mismatches.is_empty() {
        Ok(())
    } else {
        Err(mismatches)
    }
}
