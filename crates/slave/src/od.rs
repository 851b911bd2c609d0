//! The object dictionary: typed values, access rights, and a table implementation.
//!
//! The SDO server and the PDO code talk to a device through the [`ObjectDictionary`] trait. A
//! device either uses the table [`Dictionary`] directly (both emulators do) or wraps it to
//! compute some values on demand.
//!
//! Scalar entries hold a [`Value`] (at most 4 bytes, what PDOs map); byte-string entries
//! (VISIBLE_STRING, OCTET_STRING, DOMAIN: device name, versions, vendor parameters) hold bytes
//! of any length, read and written through [`ObjectDictionary::read_bytes`] and
//! [`ObjectDictionary::write_bytes`] by the segmented SDO server, never mapped.

use std::fmt;
use std::ops::RangeInclusive;

pub use protocol::heartbeat::Reset;
pub use protocol::od::{Access, DataType, Index, ObjectAddr};
pub use protocol::pdo::MappingEntry;

/// A typed scalar object value. Every type fits an expedited SDO transfer (at most 4 bytes);
/// byte strings are kept apart (see [`Entry::bytes`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Value {
    /// BOOLEAN (one byte over SDO, one bit in a PDO).
    Bool(bool),
    /// INTEGER8.
    I8(i8),
    /// INTEGER16.
    I16(i16),
    /// INTEGER32.
    I32(i32),
    /// UNSIGNED8.
    U8(u8),
    /// UNSIGNED16.
    U16(u16),
    /// UNSIGNED32.
    U32(u32),
    /// REAL32.
    F32(f32),
}

impl Value {
    /// Return the CiA 301 data type of the value.
    pub const fn data_type(self) -> DataType {
        match self {
            Value::Bool(_) => DataType::Boolean,
            Value::I8(_) => DataType::Integer8,
            Value::I16(_) => DataType::Integer16,
            Value::I32(_) => DataType::Integer32,
            Value::U8(_) => DataType::Unsigned8,
            Value::U16(_) => DataType::Unsigned16,
            Value::U32(_) => DataType::Unsigned32,
            Value::F32(_) => DataType::Real32,
        }
    }

    /// Return the value's size in an SDO transfer, in bytes.
    pub const fn size(self) -> usize {
        match self {
            Value::Bool(_) | Value::I8(_) | Value::U8(_) => 1,
            Value::I16(_) | Value::U16(_) => 2,
            Value::I32(_) | Value::U32(_) | Value::F32(_) => 4,
        }
    }

    /// Return the raw bits, zero-extended to 32 bits (the little-endian wire image).
    pub fn raw(self) -> u32 {
        match self {
            Value::Bool(b) => u32::from(b),
            Value::I8(v) => u32::from(v as u8),
            Value::I16(v) => u32::from(v as u16),
            Value::I32(v) => v as u32,
            Value::U8(v) => u32::from(v),
            Value::U16(v) => u32::from(v),
            Value::U32(v) => v,
            Value::F32(v) => v.to_bits(),
        }
    }

    /// Return the value as its little-endian bytes: a buffer and the used length.
    pub fn to_le_bytes(self) -> ([u8; 4], usize) {
        (self.raw().to_le_bytes(), self.size())
    }

    /// Rebuild a value of type `data_type` from its raw bits (higher bits are ignored).
    ///
    /// `None` for a data type that is not one of [`Value`]'s.
    pub fn from_raw(data_type: DataType, raw: u32) -> Option<Value> {
        Some(match data_type {
            DataType::Boolean => Value::Bool(raw & 1 != 0),
            DataType::Integer8 => Value::I8(raw as u8 as i8),
            DataType::Integer16 => Value::I16(raw as u16 as i16),
            DataType::Integer32 => Value::I32(raw as i32),
            DataType::Unsigned8 => Value::U8(raw as u8),
            DataType::Unsigned16 => Value::U16(raw as u16),
            DataType::Unsigned32 => Value::U32(raw),
            DataType::Real32 => Value::F32(f32::from_bits(raw)),
            DataType::VisibleString
            | DataType::OctetString
            | DataType::Domain
            | DataType::Unknown(_) => return None,
        })
    }

    /// Decode exactly [`Value::size`] little-endian bytes of type `data_type`.
    ///
    /// # Errors
    /// [`OdError::LengthMismatch`] if `bytes` has another length, [`OdError::DataType`] for a
    /// type this crate does not store.
    pub fn from_le_bytes(data_type: DataType, bytes: &[u8]) -> Result<Value, OdError> {
        let size = type_size(data_type).ok_or(OdError::DataType)?;
        if bytes.len() != size {
            return Err(OdError::LengthMismatch);
        }
        let mut buf = [0; 4];
        buf[..size].copy_from_slice(bytes);
        Value::from_raw(data_type, u32::from_le_bytes(buf)).ok_or(OdError::DataType)
    }

    /// Return the value as a real number (exact for every integer type).
    pub fn as_f64(self) -> f64 {
        match self {
            Value::Bool(b) => f64::from(u8::from(b)),
            Value::I8(v) => f64::from(v),
            Value::I16(v) => f64::from(v),
            Value::I32(v) => f64::from(v),
            Value::U8(v) => f64::from(v),
            Value::U16(v) => f64::from(v),
            Value::U32(v) => f64::from(v),
            Value::F32(v) => f64::from(v),
        }
    }

    /// Return an integer value widened to `i64` (`None` for REAL32).
    pub fn as_i64(self) -> Option<i64> {
        match self {
            Value::Bool(b) => Some(i64::from(b)),
            Value::I8(v) => Some(i64::from(v)),
            Value::I16(v) => Some(i64::from(v)),
            Value::I32(v) => Some(i64::from(v)),
            Value::U8(v) => Some(i64::from(v)),
            Value::U16(v) => Some(i64::from(v)),
            Value::U32(v) => Some(i64::from(v)),
            Value::F32(_) => None,
        }
    }
}

impl fmt::Display for Value {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Value::Bool(v) => write!(f, "{v}"),
            Value::I8(v) => write!(f, "{v}"),
            Value::I16(v) => write!(f, "{v}"),
            Value::I32(v) => write!(f, "{v}"),
            Value::U8(v) => write!(f, "{v}"),
            Value::U16(v) => write!(f, "{v}"),
            Value::U32(v) => write!(f, "{v:#x}"),
            Value::F32(v) => write!(f, "{v}"),
        }
    }
}

/// Size in bytes of a scalar data type in an SDO transfer, `None` for byte strings and
/// unknown types.
pub const fn type_size(data_type: DataType) -> Option<usize> {
    match data_type {
        DataType::Boolean | DataType::Integer8 | DataType::Unsigned8 => Some(1),
        DataType::Integer16 | DataType::Unsigned16 => Some(2),
        DataType::Integer32 | DataType::Unsigned32 | DataType::Real32 => Some(4),
        DataType::VisibleString
        | DataType::OctetString
        | DataType::Domain
        | DataType::Unknown(_) => None,
    }
}

/// Why the dictionary refused an access. The SDO server turns each into its abort code.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum OdError {
    /// The object (index) does not exist: abort 0x0602_0000.
    NoObject,
    /// The object exists but the sub-index does not: abort 0x0609_0011.
    NoSubIndex,
    /// Write to a read-only or constant object: abort 0x0601_0002.
    ReadOnly,
    /// Read of a write-only object: abort 0x0601_0001.
    WriteOnly,
    /// The data length does not match the object's type: abort 0x0607_0010.
    LengthMismatch,
    /// The value is outside the object's range: abort 0x0609_0030.
    ValueRange,
    /// The object cannot be written in the present NMT or device state: abort 0x0800_0022.
    DeviceState,
    /// A PDO mapping names an object that cannot be mapped: abort 0x0604_0041.
    CannotMap,
    /// A PDO mapping exceeds the 64 bits of a frame: abort 0x0604_0042.
    PdoTooLong,
    /// The value conflicts with another parameter: abort 0x0604_0043.
    Incompatible,
    /// The value has a type other than the object's: abort 0x0607_0010.
    DataType,
    /// The bytes are more than the object holds: abort 0x0607_0012.
    TooLong,
}

impl OdError {
    /// The CiA 301 SDO abort code of this error.
    pub const fn abort_code(self) -> u32 {
        match self {
            OdError::NoObject => 0x0602_0000,
            OdError::NoSubIndex => 0x0609_0011,
            OdError::ReadOnly => 0x0601_0002,
            OdError::WriteOnly => 0x0601_0001,
            OdError::LengthMismatch | OdError::DataType => 0x0607_0010,
            OdError::ValueRange => 0x0609_0030,
            OdError::DeviceState => 0x0800_0022,
            OdError::CannotMap => 0x0604_0041,
            OdError::PdoTooLong => 0x0604_0042,
            OdError::Incompatible => 0x0604_0043,
            OdError::TooLong => 0x0607_0012,
        }
    }
}

impl fmt::Display for OdError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            OdError::NoObject => "object does not exist",
            OdError::NoSubIndex => "sub-index does not exist",
            OdError::ReadOnly => "object is read-only",
            OdError::WriteOnly => "object is write-only",
            OdError::LengthMismatch => "data length does not match the object",
            OdError::ValueRange => "value out of range",
            OdError::DeviceState => "not writable in the present device state",
            OdError::CannotMap => "object cannot be mapped to a PDO",
            OdError::PdoTooLong => "PDO mapping exceeds 64 bits",
            OdError::Incompatible => "value conflicts with another parameter",
            OdError::DataType => "value has the wrong data type",
            OdError::TooLong => "more bytes than the object holds",
        })
    }
}

impl std::error::Error for OdError {}

/// What the SDO server and the PDO code need to know about one entry.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EntryInfo {
    /// The entry's type (fixes its size).
    pub data_type: DataType,
    /// SDO access rights.
    pub access: Access,
    /// Writable only while the node is pre-operational (PDO parameters).
    pub pre_operational_only: bool,
    /// May be mapped into a PDO.
    pub pdo_mappable: bool,
}

/// The object dictionary of a device, as seen by the SDO server and the PDO code.
///
/// `read` and `write` do not check access rights or NMT state: the SDO server does that from
/// [`ObjectDictionary::info`] before it calls them. `write` checks the value (range and
/// consistency) and stores it.
pub trait ObjectDictionary {
    /// Describe an entry.
    ///
    /// # Errors
    /// [`OdError::NoObject`] or [`OdError::NoSubIndex`].
    fn info(&self, addr: ObjectAddr) -> Result<EntryInfo, OdError>;

    /// Read an entry's current value.
    ///
    /// # Errors
    /// [`OdError::NoObject`] or [`OdError::NoSubIndex`].
    fn read(&self, addr: ObjectAddr) -> Result<Value, OdError>;

    /// Check and store a value of the entry's type.
    ///
    /// # Errors
    /// Unknown entry, [`OdError::DataType`], [`OdError::ValueRange`], or a consistency error.
    fn write(&mut self, addr: ObjectAddr, value: Value) -> Result<(), OdError>;

    /// Read a byte-string entry (VISIBLE_STRING, OCTET_STRING, DOMAIN).
    ///
    /// # Errors
    /// Unknown entry, or [`OdError::DataType`] for a scalar entry (and by default: a
    /// dictionary without byte strings).
    fn read_bytes(&self, addr: ObjectAddr) -> Result<&[u8], OdError> {
        self.info(addr)?;
        Err(OdError::DataType)
    }

    /// Check and store the bytes of a byte-string entry.
    ///
    /// # Errors
    /// Unknown entry, [`OdError::DataType`] for a scalar entry, [`OdError::TooLong`] for more
    /// bytes than the entry holds.
    fn write_bytes(&mut self, addr: ObjectAddr, bytes: &[u8]) -> Result<(), OdError> {
        let _ = bytes;
        self.info(addr)?;
        Err(OdError::DataType)
    }

    /// Return entries to their power-on values: communication parameters (0x1000..=0x1FFF)
    /// for [`Reset::Communication`], everything for [`Reset::Application`].
    fn reset(&mut self, scope: Reset);

    /// A number that changes whenever an entry of the communication area (0x1000..=0x1FFF)
    /// may have changed, by any path: what lets a reader cache values read from there (the
    /// slave core keeps the PDO communication parameters it looks up on every frame).
    fn communication_generation(&self) -> u64;
}

/// True for an address in the communication area (0x1000..=0x1FFF).
const fn is_communication(addr: ObjectAddr) -> bool {
    matches!(addr.index.0, 0x1000..=0x1FFF)
}

/// One entry of a [`Dictionary`]: rights, value, power-on value and range.
#[derive(Debug, Clone, PartialEq)]
pub struct Entry {
    info: EntryInfo,
    /// The scalar value (a placeholder for a byte string).
    value: Value,
    default: Value,
    range: Option<RangeInclusive<f64>>,
    /// The value of a byte-string entry, kept out of line: scalars are what every frame
    /// touches.
    bytes: Option<Box<Bytes>>,
}

/// The value of a byte-string entry.
#[derive(Debug, Clone, PartialEq)]
struct Bytes {
    value: Vec<u8>,
    default: Vec<u8>,
    /// The most bytes a write may store.
    capacity: usize,
}

/// The capacity of a writable byte-string entry unless [`Entry::capacity`] sets another.
pub const DEFAULT_BYTES_CAPACITY: usize = 255;

impl Entry {
    /// An entry with `access` and power-on value `value` (whose type is the entry's type).
    pub fn new(access: Access, value: Value) -> Entry {
        Entry {
            info: EntryInfo {
                data_type: value.data_type(),
                access,
                pre_operational_only: false,
                pdo_mappable: false,
            },
            value,
            default: value,
            range: None,
            bytes: None,
        }
    }

    /// A byte-string entry of `data_type` (VISIBLE_STRING, OCTET_STRING or DOMAIN; any other
    /// type is taken as DOMAIN) with power-on value `value`. A write may store up to
    /// [`DEFAULT_BYTES_CAPACITY`] bytes, or the length of `value` if longer.
    pub fn bytes(access: Access, data_type: DataType, value: &[u8]) -> Entry {
        let data_type = if data_type.is_bytes() {
            data_type
        } else {
            DataType::Domain
        };
        let mut entry = Entry::new(access, Value::U8(0));
        entry.info.data_type = data_type;
        entry.bytes = Some(Box::new(Bytes {
            value: value.to_vec(),
            default: value.to_vec(),
            capacity: DEFAULT_BYTES_CAPACITY.max(value.len()),
        }));
        entry
    }

    /// A VISIBLE_STRING entry.
    pub fn visible_string(access: Access, text: &str) -> Entry {
        Entry::bytes(access, DataType::VisibleString, text.as_bytes())
    }

    /// Let writes of a byte-string entry store at most `capacity` bytes (no effect on a
    /// scalar entry).
    pub fn capacity(mut self, capacity: usize) -> Entry {
        if let Some(bytes) = &mut self.bytes {
            bytes.capacity = capacity;
        }
        self
    }

    /// A read-only entry.
    pub fn ro(value: Value) -> Entry {
        Entry::new(Access::ReadOnly, value)
    }

    /// A read-write entry.
    pub fn rw(value: Value) -> Entry {
        Entry::new(Access::ReadWrite, value)
    }

    /// A constant entry.
    pub fn constant(value: Value) -> Entry {
        Entry::new(Access::Const, value)
    }

    /// Allow mapping into PDOs.
    pub fn mappable(mut self) -> Entry {
        self.info.pdo_mappable = true;
        self
    }

    /// Allow writes only while the node is pre-operational.
    pub fn pre_operational_only(mut self) -> Entry {
        self.info.pre_operational_only = true;
        self
    }

    /// Refuse SDO writes outside `min..=max` (compared as real numbers).
    pub fn range(mut self, min: f64, max: f64) -> Entry {
        self.range = Some(min..=max);
        self
    }

    /// Return the entry's description.
    pub fn info(&self) -> EntryInfo {
        self.info
    }

    /// Return the current value (of a scalar entry; see [`Entry::bytes_value`]).
    pub fn value(&self) -> Value {
        self.value
    }

    /// Return the current bytes of a byte-string entry, `None` for a scalar entry.
    pub fn bytes_value(&self) -> Option<&[u8]> {
        self.bytes.as_deref().map(|b| b.value.as_slice())
    }
}

/// A table object dictionary: what both emulators use.
///
/// Besides the checks of the trait, writing sub-index 0 of a PDO mapping (0x1600..=0x17FF,
/// 0x1A00..=0x1BFF) validates the mapping it enables: every mapped object exists, is mappable,
/// has the mapped length, and the whole fits in 64 bits.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Dictionary {
    /// The addresses as `index << 8 | sub`, sorted: a node loop looks entries up on every
    /// frame, and a binary search over this beats a tree walk several times over.
    keys: Vec<u32>,
    /// The entries, in the order of `keys`.
    entries: Vec<(ObjectAddr, Entry)>,
    /// Counts changes that may have touched the communication area.
    communication_generation: u64,
}

/// Where an entry was found in a [`Dictionary`]: [`Dictionary::set_at`] goes straight there,
/// for the process values a device sets on every cycle. An insertion that moves the entry only
/// costs the slot's next use a search.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Slot {
    addr: ObjectAddr,
    position: usize,
}

impl Slot {
    /// The address the slot stands for.
    pub fn addr(self) -> ObjectAddr {
        self.addr
    }
}

/// The sort key of an address.
fn key(addr: ObjectAddr) -> u32 {
    u32::from(addr.index.0) << 8 | u32::from(addr.sub)
}

impl Dictionary {
    /// An empty dictionary.
    pub fn new() -> Dictionary {
        Dictionary::default()
    }

    /// Where `addr` is, or would be inserted.
    fn position(&self, addr: ObjectAddr) -> Result<usize, usize> {
        self.keys.binary_search(&key(addr))
    }

    fn lookup(&self, addr: ObjectAddr) -> Option<&Entry> {
        let i = self.position(addr).ok()?;
        self.entries.get(i).map(|(_, entry)| entry)
    }

    /// Add (or replace) an entry.
    pub fn insert(&mut self, addr: ObjectAddr, entry: Entry) -> &mut Dictionary {
        self.touch(addr);
        match self.position(addr) {
            Ok(i) => self.entries[i].1 = entry,
            Err(i) => {
                self.keys.insert(i, key(addr));
                self.entries.insert(i, (addr, entry));
            }
        }
        self
    }

    /// Add a record or array: sub-index 0 (read-only u8, the highest sub-index) and `subs`.
    pub fn insert_record(
        &mut self,
        index: Index,
        subs: impl IntoIterator<Item = (u8, Entry)>,
    ) -> &mut Dictionary {
        let mut highest = 0;
        for (sub, entry) in subs {
            highest = highest.max(sub);
            self.insert(index.sub(sub), entry);
        }
        self.insert(index.sub(0), Entry::ro(Value::U8(highest)))
    }

    /// Return an entry.
    pub fn entry(&self, addr: ObjectAddr) -> Option<&Entry> {
        self.lookup(addr)
    }

    /// Iterate over all entries in address order.
    pub fn entries(&self) -> impl Iterator<Item = (ObjectAddr, &Entry)> {
        self.entries.iter().map(|(addr, entry)| (*addr, entry))
    }

    /// Return a scalar entry's value.
    pub fn get(&self, addr: ObjectAddr) -> Option<Value> {
        self.lookup(addr)
            .filter(|e| e.bytes.is_none())
            .map(|e| e.value)
    }

    /// Return a byte-string entry's bytes.
    pub fn get_bytes(&self, addr: ObjectAddr) -> Option<&[u8]> {
        self.lookup(addr).and_then(Entry::bytes_value)
    }

    /// Return an integer entry's value widened to `i64`.
    pub fn get_i64(&self, addr: ObjectAddr) -> Option<i64> {
        self.get(addr).and_then(Value::as_i64)
    }

    /// Return an entry's value as a real number.
    pub fn get_f64(&self, addr: ObjectAddr) -> Option<f64> {
        self.get(addr).map(Value::as_f64)
    }

    /// Set a value from the device side: no access-right or range check, but the type must
    /// match the entry's.
    ///
    /// # Errors
    /// Unknown entry or [`OdError::DataType`].
    pub fn set(&mut self, addr: ObjectAddr, value: Value) -> Result<(), OdError> {
        self.set_at(self.slot(addr), value)
    }

    /// The slot of `addr` (which may not exist yet: setting it then fails as [`Dictionary::set`]).
    pub fn slot(&self, addr: ObjectAddr) -> Slot {
        Slot {
            addr,
            position: self.position(addr).unwrap_or(usize::MAX),
        }
    }

    /// [`Dictionary::set`] through a slot.
    ///
    /// # Errors
    /// As [`Dictionary::set`].
    pub fn set_at(&mut self, slot: Slot, value: Value) -> Result<(), OdError> {
        let addr = slot.addr;
        let position = if self.keys.get(slot.position) == Some(&key(addr)) {
            slot.position
        } else {
            self.position(addr).map_err(|_| self.missing(addr))?
        };
        self.touch(addr);
        let entry = &mut self.entries[position].1;
        if entry.info.data_type != value.data_type() {
            return Err(OdError::DataType);
        }
        entry.value = value;
        Ok(())
    }

    /// Set the value and the power-on value of an entry (configuration at start-up).
    ///
    /// # Errors
    /// As [`Dictionary::set`].
    pub fn set_default(&mut self, addr: ObjectAddr, value: Value) -> Result<(), OdError> {
        self.set(addr, value)?;
        self.entry_mut(addr)?.default = value;
        Ok(())
    }

    /// Note a change that may touch `addr`.
    fn touch(&mut self, addr: ObjectAddr) {
        if is_communication(addr) {
            self.communication_generation = self.communication_generation.wrapping_add(1);
        }
    }

    fn entry_mut(&mut self, addr: ObjectAddr) -> Result<&mut Entry, OdError> {
        match self.position(addr) {
            Ok(i) => Ok(&mut self.entries[i].1),
            Err(_) => Err(self.missing(addr)),
        }
    }

    /// The error for an address that is not in the table.
    fn missing(&self, addr: ObjectAddr) -> OdError {
        let first = key(addr.index.sub(0));
        let last = key(addr.index.sub(u8::MAX));
        let i = self.keys.partition_point(|&k| k < first);
        if self.keys.get(i).is_some_and(|&k| k <= last) {
            OdError::NoSubIndex
        } else {
            OdError::NoObject
        }
    }

    /// Check the mapping that writing `count` to sub-index 0 of `index` would enable.
    fn check_mapping(&self, index: Index, count: u8) -> Result<(), OdError> {
        if count > 8 {
            return Err(OdError::ValueRange);
        }
        let mut bits = 0u32;
        for sub in 1..=count {
            let raw = self
                .get(index.sub(sub))
                .map(Value::raw)
                .ok_or(OdError::ValueRange)?;
            let mapped = MappingEntry(raw);
            let info = self.info(mapped.addr()).map_err(|_| OdError::CannotMap)?;
            if !info.pdo_mappable || info.data_type.bits() != Some(mapped.bits()) {
                return Err(OdError::CannotMap);
            }
            bits += u32::from(mapped.bits());
        }
        if bits > 64 {
            return Err(OdError::PdoTooLong);
        }
        Ok(())
    }
}

/// True for the index of a PDO mapping parameter (RPDO 0x1600.., TPDO 0x1A00..).
pub const fn is_pdo_mapping(index: Index) -> bool {
    matches!(index.0, 0x1600..=0x17FF | 0x1A00..=0x1BFF)
}

impl ObjectDictionary for Dictionary {
    fn info(&self, addr: ObjectAddr) -> Result<EntryInfo, OdError> {
        self.lookup(addr)
            .map(|e| e.info)
            .ok_or_else(|| self.missing(addr))
    }

    fn read(&self, addr: ObjectAddr) -> Result<Value, OdError> {
        match self.lookup(addr) {
            Some(e) if e.bytes.is_none() => Ok(e.value),
            Some(_) => Err(OdError::DataType),
            None => Err(self.missing(addr)),
        }
    }

    fn read_bytes(&self, addr: ObjectAddr) -> Result<&[u8], OdError> {
        let entry = self.lookup(addr).ok_or_else(|| self.missing(addr))?;
        entry.bytes_value().ok_or(OdError::DataType)
    }

    fn write_bytes(&mut self, addr: ObjectAddr, bytes: &[u8]) -> Result<(), OdError> {
        let entry = self.lookup(addr).ok_or_else(|| self.missing(addr))?;
        let capacity = entry.bytes.as_ref().ok_or(OdError::DataType)?.capacity;
        if bytes.len() > capacity {
            return Err(OdError::TooLong);
        }
        self.touch(addr);
        if let Some(stored) = &mut self.entry_mut(addr)?.bytes {
            stored.value.clear();
            stored.value.extend_from_slice(bytes);
        }
        Ok(())
    }

    fn write(&mut self, addr: ObjectAddr, value: Value) -> Result<(), OdError> {
        let entry = self.lookup(addr).ok_or_else(|| self.missing(addr))?;
        if entry.info.data_type != value.data_type() {
            return Err(OdError::DataType);
        }
        if let Some(range) = &entry.range {
            if !range.contains(&value.as_f64()) {
                return Err(OdError::ValueRange);
            }
        }
        if addr.sub == 0 && is_pdo_mapping(addr.index) {
            if let Value::U8(count) = value {
                self.check_mapping(addr.index, count)?;
            }
        }
        self.touch(addr);
        self.entry_mut(addr)?.value = value;
        Ok(())
    }

    fn communication_generation(&self) -> u64 {
        self.communication_generation
    }

    fn reset(&mut self, scope: Reset) {
        self.communication_generation = self.communication_generation.wrapping_add(1);
        for (addr, entry) in &mut self.entries {
            let communication = (0x1000..=0x1FFF).contains(&addr.index.0);
            if communication || scope == Reset::Application {
                entry.value = entry.default;
                if let Some(bytes) = &mut entry.bytes {
                    bytes.value.clone_from(&bytes.default);
                }
            }
        }
    }
}

#[cfg(test)]
mod test {
    use super::*;

    const VAR: ObjectAddr = ObjectAddr::new(0x2000, 0);
    const RECORD: Index = Index(0x2100);
    const APP: ObjectAddr = ObjectAddr::new(0x6000, 0);
    const COMM: ObjectAddr = ObjectAddr::new(0x1017, 0);

    fn dictionary() -> Dictionary {
        let mut od = Dictionary::new();
        od.insert(VAR, Entry::rw(Value::I16(-3)).range(-100.0, 100.0))
            .insert_record(
                RECORD,
                [(1, Entry::ro(Value::U32(7))), (3, Entry::rw(Value::U8(1)))],
            )
            .insert(APP, Entry::rw(Value::U16(5)))
            .insert(COMM, Entry::rw(Value::U16(100)));
        od
    }

    #[test]
    fn value_wire_images() {
        assert_eq!(Value::I16(-2).to_le_bytes(), ([0xFE, 0xFF, 0, 0], 2));
        assert_eq!(Value::I32(-1).raw(), 0xFFFF_FFFF);
        assert_eq!(Value::I8(-128).raw(), 0x80);
        assert_eq!(Value::F32(1.0).raw(), 0x3F80_0000);
        assert_eq!(
            Value::from_le_bytes(DataType::Integer16, &[0xFE, 0xFF]),
            Ok(Value::I16(-2))
        );
        assert_eq!(
            Value::from_le_bytes(DataType::Integer16, &[0xFE]),
            Err(OdError::LengthMismatch)
        );
        assert_eq!(
            Value::from_le_bytes(DataType::VisibleString, &[0x41]),
            Err(OdError::DataType)
        );
        for v in [
            Value::Bool(true),
            Value::I8(-5),
            Value::I16(-300),
            Value::I32(-70_000),
            Value::U8(200),
            Value::U16(60_000),
            Value::U32(0xDEAD_BEEF),
            Value::F32(-2.5),
        ] {
            let (bytes, len) = v.to_le_bytes();
            assert_eq!(Value::from_le_bytes(v.data_type(), &bytes[..len]), Ok(v));
            assert_eq!(type_size(v.data_type()), Some(v.size()));
        }
    }

    #[test]
    fn missing_object_or_sub() {
        let od = dictionary();
        assert_eq!(od.info(ObjectAddr::new(0x2001, 0)), Err(OdError::NoObject));
        assert_eq!(od.read(RECORD.sub(2)), Err(OdError::NoSubIndex));
        assert_eq!(od.read(VAR.index.sub(1)), Err(OdError::NoSubIndex));
        assert_eq!(od.read(RECORD.sub(0)), Ok(Value::U8(3)));
    }

    #[test]
    fn a_slot_sets_its_entry_even_after_the_table_moved() {
        let mut od = dictionary();
        let slot = od.slot(APP);
        od.set_at(slot, Value::U16(6)).unwrap();
        assert_eq!(od.get(APP), Some(Value::U16(6)));
        // An entry inserted before it shifts every later one: the slot finds it again.
        od.insert(ObjectAddr::new(0x1000, 0), Entry::ro(Value::U32(0)));
        od.set_at(slot, Value::U16(7)).unwrap();
        assert_eq!(od.get(APP), Some(Value::U16(7)));
        assert_eq!(od.get(ObjectAddr::new(0x1000, 0)), Some(Value::U32(0)));
        // The type is checked as by `set`, and a slot of a missing entry fails as `set` does.
        assert_eq!(od.set_at(slot, Value::Bool(true)), Err(OdError::DataType));
        let missing = od.slot(ObjectAddr::new(0x2001, 0));
        assert_eq!(
            od.set_at(missing, Value::U8(0)),
            od.set(ObjectAddr::new(0x2001, 0), Value::U8(0))
        );
        let sub = od.slot(RECORD.sub(9));
        assert_eq!(od.set_at(sub, Value::U8(0)), Err(OdError::NoSubIndex));
    }

    #[test]
    fn write_checks_type_and_range() {
        let mut od = dictionary();
        assert_eq!(od.write(VAR, Value::I16(100)), Ok(()));
        assert_eq!(od.write(VAR, Value::I16(101)), Err(OdError::ValueRange));
        assert_eq!(od.write(VAR, Value::U16(1)), Err(OdError::DataType));
        assert_eq!(od.get(VAR), Some(Value::I16(100)));
        // The device side bypasses the range but not the type.
        assert_eq!(od.set(VAR, Value::I16(1000)), Ok(()));
        assert_eq!(od.set(VAR, Value::I32(1)), Err(OdError::DataType));
        assert_eq!(od.get_i64(VAR), Some(1000));
    }

    #[test]
    fn reset_scopes() {
        let mut od = dictionary();
        od.set(APP, Value::U16(9)).unwrap();
        od.set(COMM, Value::U16(500)).unwrap();
        od.reset(Reset::Communication);
        assert_eq!(od.get(APP), Some(Value::U16(9)));
        assert_eq!(od.get(COMM), Some(Value::U16(100)));
        od.set(COMM, Value::U16(500)).unwrap();
        od.reset(Reset::Application);
        assert_eq!(od.get(APP), Some(Value::U16(5)));
        assert_eq!(od.get(COMM), Some(Value::U16(100)));
        od.set_default(APP, Value::U16(42)).unwrap();
        od.reset(Reset::Application);
        assert_eq!(od.get(APP), Some(Value::U16(42)));
    }

    #[test]
    fn mapping_validation() {
        let mapping = Index(0x1A00);
        let mut od = Dictionary::new();
        od.insert(APP, Entry::ro(Value::U16(0)).mappable())
            .insert(VAR, Entry::rw(Value::I32(0)))
            .insert(
                ObjectAddr::new(0x6001, 0),
                Entry::ro(Value::U32(0)).mappable(),
            )
            .insert_record(
                mapping,
                (1..=8).map(|sub| (sub, Entry::rw(Value::U32(0)).pre_operational_only())),
            );
        let map = |addr: ObjectAddr, bits| Value::U32(MappingEntry::new(addr, bits).0);
        od.write(mapping.sub(1), map(APP, 16)).unwrap();
        assert_eq!(od.write(mapping.sub(0), Value::U8(1)), Ok(()));
        // Wrong length for the object's type.
        od.write(mapping.sub(1), map(APP, 8)).unwrap();
        assert_eq!(
            od.write(mapping.sub(0), Value::U8(1)),
            Err(OdError::CannotMap)
        );
        // Not mappable, then not existing.
        od.write(mapping.sub(1), map(VAR, 32)).unwrap();
        assert_eq!(
            od.write(mapping.sub(0), Value::U8(1)),
            Err(OdError::CannotMap)
        );
        od.write(mapping.sub(1), map(ObjectAddr::new(0x5555, 0), 32))
            .unwrap();
        assert_eq!(
            od.write(mapping.sub(0), Value::U8(1)),
            Err(OdError::CannotMap)
        );
        // Three 32-bit objects are 96 bits.
        for sub in 1..=3 {
            od.write(mapping.sub(sub), map(ObjectAddr::new(0x6001, 0), 32))
                .unwrap();
        }
        assert_eq!(od.write(mapping.sub(0), Value::U8(2)), Ok(()));
        assert_eq!(
            od.write(mapping.sub(0), Value::U8(3)),
            Err(OdError::PdoTooLong)
        );
        assert_eq!(
            od.write(mapping.sub(0), Value::U8(9)),
            Err(OdError::ValueRange)
        );
        assert_eq!(od.get(mapping.sub(0)), Some(Value::U8(2)));
    }

    #[test]
    fn abort_codes() {
        assert_eq!(OdError::NoObject.abort_code(), 0x0602_0000);
        assert_eq!(OdError::NoSubIndex.abort_code(), 0x0609_0011);
        assert_eq!(OdError::LengthMismatch.abort_code(), 0x0607_0010);
        assert_eq!(OdError::ReadOnly.abort_code(), 0x0601_0002);
        assert_eq!(OdError::WriteOnly.abort_code(), 0x0601_0001);
        assert_eq!(OdError::ValueRange.abort_code(), 0x0609_0030);
        assert_eq!(OdError::DeviceState.abort_code(), 0x0800_0022);
    }
}
