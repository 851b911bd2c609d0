//! Process data objects driven by the object dictionary: parameters, mapping, packing.
//!
//! A PDO's content is whatever its mapping parameter names, so a master that remaps a PDO in
//! pre-operational gets what it configured. Values are packed little-endian, bit by bit, in
//! mapping order (CiA 301 §7.4.7.1).

use arrayvec::ArrayVec;
use protocol::id::CobId;
use protocol::od::{Index, ObjectAddr, pdo_communication};

use protocol::pdo::{MAX_ENTRIES, MappingEntry, PdoMapping, sign_extend};

use crate::od::{Dictionary, Entry, ObjectDictionary, OdError, Value};

/// Bit 31 of a PDO COB-ID entry: the PDO does not exist / is not valid.
pub const COB_ID_INVALID: u32 = 1 << 31;
/// Bit 30 of a PDO COB-ID entry: no RTR allowed on this PDO.
pub const COB_ID_NO_RTR: u32 = 1 << 30;

/// Transmission types of the PDO communication parameter (sub-index 2).
pub mod transmission {
    /// Synchronous, acyclic: sent on the SYNC after an application event.
    pub const SYNC_ACYCLIC: u8 = 0;
    /// Highest cyclic synchronous type: sent every n-th SYNC for n in 1..=240.
    pub const SYNC_MAX: u8 = 240;
    /// Event-driven, manufacturer-specific: sent by the event timer.
    pub const EVENT_MANUFACTURER: u8 = 254;
    /// Event-driven, device-profile-specific: sent by the event timer, and on a change of
    /// its mapped values where the device asks ([`Slave::changed_tpdos`]).
    ///
    /// [`Slave::changed_tpdos`]: crate::Slave::changed_tpdos
    pub const EVENT_PROFILE: u8 = 255;
}

/// The direction of a PDO.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Direction {
    /// Received by this node (0x1400.., 0x1600..).
    Receive,
    /// Transmitted by this node (0x1800.., 0x1A00..).
    Transmit,
}

impl Direction {
    /// The communication parameter index of PDO `n` (1..=512).
    pub const fn communication(self, n: u16) -> Option<Index> {
        match self {
            Direction::Receive => Index::rpdo_communication(n),
            Direction::Transmit => Index::tpdo_communication(n),
        }
    }

    /// The mapping parameter index of PDO `n` (1..=512).
    pub const fn mapping(self, n: u16) -> Option<Index> {
        match self {
            Direction::Receive => Index::rpdo_mapping(n),
            Direction::Transmit => Index::tpdo_mapping(n),
        }
    }
}

/// The communication parameters of one PDO, as read from the dictionary.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PdoParams {
    /// The frame identifier.
    pub cob_id: CobId,
    /// False if bit 31 of the COB-ID entry is set (the PDO is switched off).
    pub valid: bool,
    /// Transmission type (sub-index 2).
    pub transmission_type: u8,
    /// Event timer in ms (sub-index 5, 0 = off); for an RPDO the deadline-monitoring timeout.
    pub event_timer_ms: u16,
}

impl PdoParams {
    /// True for the cyclic synchronous types 1..=240 (and the acyclic type 0).
    pub fn is_synchronous(&self) -> bool {
        self.transmission_type <= transmission::SYNC_MAX
    }

    /// True for the event-driven types 254 and 255.
    pub fn is_event_driven(&self) -> bool {
        self.transmission_type >= transmission::EVENT_MANUFACTURER
    }
}

/// Read the communication parameters of PDO `n`.
///
/// # Errors
/// [`OdError::NoObject`] if the PDO does not exist; a wrong-typed entry gives
/// [`OdError::DataType`].
pub fn params(
    od: &impl ObjectDictionary,
    direction: Direction,
    n: u16,
) -> Result<PdoParams, OdError> {
    let index = direction.communication(n).ok_or(OdError::NoObject)?;
    let raw_cob = u32_of(od.read(index.sub(pdo_communication::COB_ID))?)?;
    let transmission_type = match od.read(index.sub(pdo_communication::TRANSMISSION_TYPE))? {
        Value::U8(t) => t,
        _ => return Err(OdError::DataType),
    };
    let event_timer_ms = match od.read(index.sub(pdo_communication::EVENT_TIMER)) {
        Ok(Value::U16(ms)) => ms,
        Ok(_) => return Err(OdError::DataType),
        Err(_) => 0,
    };
    let cob_id = CobId::new((raw_cob & 0x7FF) as u16).ok_or(OdError::ValueRange)?;
    Ok(PdoParams {
        cob_id,
        valid: raw_cob & COB_ID_INVALID == 0,
        transmission_type,
        event_timer_ms,
    })
}

fn u32_of(value: Value) -> Result<u32, OdError> {
    match value {
        Value::U32(v) => Ok(v),
        _ => Err(OdError::DataType),
    }
}

/// Read the active mapping of PDO `n` (the first sub-index-0 entries).
///
/// # Errors
/// [`OdError::NoObject`] if the PDO does not exist, [`OdError::DataType`] for a malformed
/// mapping parameter, [`OdError::PdoTooLong`] for a mapping that does not fit a frame.
pub fn mapping(
    od: &impl ObjectDictionary,
    direction: Direction,
    n: u16,
) -> Result<PdoMapping, OdError> {
    let index = direction.mapping(n).ok_or(OdError::NoObject)?;
    let count = match od.read(index.sub(0))? {
        Value::U8(count) if usize::from(count) <= MAX_ENTRIES => count,
        Value::U8(_) => return Err(OdError::PdoTooLong),
        _ => return Err(OdError::DataType),
    };
    let mut entries = [MappingEntry(0); MAX_ENTRIES];
    for sub in 1..=count {
        entries[usize::from(sub - 1)] = MappingEntry(u32_of(od.read(index.sub(sub))?)?);
    }
    PdoMapping::new(&entries[..usize::from(count)]).map_err(|_| OdError::PdoTooLong)
}

/// A classic PDO payload.
pub type Payload = ArrayVec<u8, 8>;

/// The objects a received PDO wrote, in mapping order.
pub type Written = ArrayVec<ObjectAddr, MAX_ENTRIES>;

/// Pack the current values of the mapped objects into a PDO payload.
///
/// # Errors
/// The read error of a mapped object.
pub fn pack(od: &impl ObjectDictionary, mapping: &PdoMapping) -> Result<Payload, OdError> {
    let mut values = [0u64; MAX_ENTRIES];
    for (slot, entry) in values.iter_mut().zip(mapping.entries()) {
        *slot = u64::from(od.read(entry.addr())?.raw());
    }
    let mut out = [0; 8];
    let len = mapping
        .pack(&values[..mapping.len()], &mut out)
        .map_err(|_| OdError::PdoTooLong)?;
    let mut payload = ArrayVec::from(out);
    payload.truncate(len);
    Ok(payload)
}

/// Unpack a received PDO payload into the mapped objects; return the objects written.
///
/// A payload shorter than the mapping is refused whole (CiA 301: the PDO is not processed);
/// extra bytes are ignored. Signed objects are sign-extended from their mapped length.
///
/// # Errors
/// [`OdError::LengthMismatch`] for a short payload, or the write error of a mapped object
/// (earlier objects stay written).
pub fn unpack(
    od: &mut impl ObjectDictionary,
    mapping: &PdoMapping,
    data: &[u8],
) -> Result<Written, OdError> {
    let len = mapping.byte_len();
    let payload = data.get(..len).ok_or(OdError::LengthMismatch)?;
    let values = mapping
        .unpack(payload)
        .map_err(|_| OdError::LengthMismatch)?;
    let mut written = Written::new();
    for (entry, &raw) in mapping.entries().iter().zip(values.iter()) {
        let data_type = od.info(entry.addr())?.data_type;
        let raw = if data_type.is_signed() {
            sign_extend(raw, entry.bits()) as u64
        } else {
            raw
        };
        let value = Value::from_raw(data_type, raw as u32).ok_or(OdError::DataType)?;
        od.write(entry.addr(), value)?;
        written.push(entry.addr());
    }
    Ok(written)
}

/// Add the communication and mapping parameters of PDO `n` to a dictionary.
///
/// The COB-ID, transmission type and event timer are writable; the mapping is writable only
/// in pre-operational (its sub-index 0 validates the mapping when written).
pub fn insert(
    od: &mut Dictionary,
    direction: Direction,
    n: u16,
    params: PdoParams,
    mapped: &[MappingEntry],
) {
    let (Some(communication), Some(mapping_index)) =
        (direction.communication(n), direction.mapping(n))
    else {
        return;
    };
    let cob = u32::from(params.cob_id.raw())
        | if params.valid { 0 } else { COB_ID_INVALID }
        | if direction == Direction::Transmit {
            COB_ID_NO_RTR
        } else {
            0
        };
    od.insert_record(
        communication,
        [
            (
                pdo_communication::COB_ID,
                Entry::rw(Value::U32(cob)).pre_operational_only(),
            ),
            (
                pdo_communication::TRANSMISSION_TYPE,
                Entry::rw(Value::U8(params.transmission_type)),
            ),
            (
                pdo_communication::EVENT_TIMER,
                Entry::rw(Value::U16(params.event_timer_ms)),
            ),
        ],
    );
    od.insert_record(
        mapping_index,
        (1..=8u8).map(|sub| {
            let raw = mapped.get(usize::from(sub - 1)).map_or(0, |m| m.0);
            (sub, Entry::rw(Value::U32(raw)).pre_operational_only())
        }),
    );
    let count = u8::try_from(mapped.len().min(8)).unwrap_or(8);
    od.insert(
        mapping_index.sub(0),
        Entry::rw(Value::U8(count))
            .pre_operational_only()
            .range(0.0, 8.0),
    );
}

#[cfg(test)]
mod test {
    use super::*;
    use protocol::id::NodeId;

    const STATUSWORD: ObjectAddr = ObjectAddr::new(0x6041, 0);
    const VELOCITY: ObjectAddr = ObjectAddr::new(0x606C, 0);
    const CONTROLWORD: ObjectAddr = ObjectAddr::new(0x6040, 0);
    const TARGET: ObjectAddr = ObjectAddr::new(0x60FF, 0);
    const SMALL: ObjectAddr = ObjectAddr::new(0x2000, 0);
    const FLAG: ObjectAddr = ObjectAddr::new(0x2001, 0);

    fn node() -> NodeId {
        NodeId::new(1).unwrap()
    }

    fn drive_like() -> Dictionary {
        let mut od = Dictionary::new();
        od.insert(STATUSWORD, Entry::ro(Value::U16(0x0237)).mappable())
            .insert(VELOCITY, Entry::ro(Value::I32(-123_456)).mappable())
            .insert(CONTROLWORD, Entry::rw(Value::U16(0)).mappable())
            .insert(TARGET, Entry::rw(Value::I32(0)).mappable())
            .insert(SMALL, Entry::rw(Value::I8(0)).mappable())
            .insert(FLAG, Entry::rw(Value::Bool(false)).mappable());
        insert(
            &mut od,
            Direction::Transmit,
            1,
            PdoParams {
                cob_id: CobId::tpdo(1, node()).unwrap(),
                valid: true,
                transmission_type: 1,
                event_timer_ms: 0,
            },
            &[
                MappingEntry::new(STATUSWORD, 16),
                MappingEntry::new(VELOCITY, 32),
            ],
        );
        insert(
            &mut od,
            Direction::Receive,
            1,
            PdoParams {
                cob_id: CobId::rpdo(1, node()).unwrap(),
                valid: true,
                transmission_type: 255,
                event_timer_ms: 30,
            },
            &[
                MappingEntry::new(CONTROLWORD, 16),
                MappingEntry::new(TARGET, 32),
            ],
        );
        od
    }

    #[test]
    fn parameters_read_back() {
        let od = drive_like();
        let tpdo = params(&od, Direction::Transmit, 1).unwrap();
        assert_eq!(tpdo.cob_id.raw(), 0x181);
        assert!(tpdo.valid && tpdo.is_synchronous() && !tpdo.is_event_driven());
        assert_eq!(
            od.get(ObjectAddr::new(0x1800, 1)),
            Some(Value::U32(0x4000_0181))
        );
        let rpdo = params(&od, Direction::Receive, 1).unwrap();
        assert_eq!(rpdo.cob_id.raw(), 0x201);
        assert_eq!(rpdo.event_timer_ms, 30);
        assert!(rpdo.is_event_driven());
        assert_eq!(params(&od, Direction::Transmit, 2), Err(OdError::NoObject));
        assert_eq!(od.get(ObjectAddr::new(0x1A00, 0)), Some(Value::U8(2)));
        assert_eq!(
            od.get(ObjectAddr::new(0x1A00, 2)),
            Some(Value::U32(0x606C_0020))
        );
    }

    #[test]
    fn pack_drive_tpdo1() {
        let od = drive_like();
        let map = mapping(&od, Direction::Transmit, 1).unwrap();
        // statusword 0x0237, velocity -123456 = 0xFFFE1DC0, little-endian.
        assert_eq!(
            pack(&od, &map).unwrap()[..],
            [0x37, 0x02, 0xC0, 0x1D, 0xFE, 0xFF]
        );
    }

    #[test]
    fn unpack_drive_rpdo1() {
        let mut od = drive_like();
        let map = mapping(&od, Direction::Receive, 1).unwrap();
        let written = unpack(&mut od, &map, &[0x0F, 0x00, 0x40, 0xE2, 0x01, 0x00]).unwrap();
        assert_eq!(written[..], [CONTROLWORD, TARGET]);
        assert_eq!(od.get(CONTROLWORD), Some(Value::U16(0x000F)));
        assert_eq!(od.get(TARGET), Some(Value::I32(123_456)));
        assert_eq!(
            unpack(&mut od, &map, &[0x0F, 0x00, 0x40]),
            Err(OdError::LengthMismatch)
        );
        assert_eq!(od.get(CONTROLWORD), Some(Value::U16(0x000F)));
    }

    #[test]
    fn bit_level_packing_round_trips() {
        let mut od = drive_like();
        let map = PdoMapping::new(&[
            MappingEntry::new(FLAG, 1),
            MappingEntry::new(SMALL, 8),
            MappingEntry::new(TARGET, 32),
        ])
        .unwrap();
        od.set(FLAG, Value::Bool(true)).unwrap();
        od.set(SMALL, Value::I8(-2)).unwrap();
        od.set(TARGET, Value::I32(-5)).unwrap();
        let bytes = pack(&od, &map).unwrap();
        assert_eq!(bytes.len(), 6);
        // bit 0 = flag, bits 1..9 = 0xFE, bits 9..41 = 0xFFFFFFFB.
        assert_eq!(bytes[0], 0x01 | (0xFE << 1) as u8);
        od.set(FLAG, Value::Bool(false)).unwrap();
        od.set(SMALL, Value::I8(0)).unwrap();
        od.set(TARGET, Value::I32(0)).unwrap();
        unpack(&mut od, &map, &bytes).unwrap();
        assert_eq!(od.get(FLAG), Some(Value::Bool(true)));
        assert_eq!(od.get(SMALL), Some(Value::I8(-2)));
        assert_eq!(od.get(TARGET), Some(Value::I32(-5)));
    }

    #[test]
    fn short_mapping_sign_extends() {
        let mut od = drive_like();
        let map = PdoMapping::new(&[MappingEntry::new(TARGET, 16)]).unwrap();
        // One extra byte is ignored.
        unpack(&mut od, &map, &[0xFF, 0xFF, 0x12]).unwrap();
        assert_eq!(od.get(TARGET), Some(Value::I32(-1)));
    }

    #[test]
    fn oversized_mapping_refused() {
        let mut od = drive_like();
        // Bypass the validation of sub-index 0, as a corrupted dictionary would.
        for sub in 1..=3 {
            od.set(
                ObjectAddr::new(0x1A00, sub),
                Value::U32(MappingEntry::new(TARGET, 32).0),
            )
            .unwrap();
        }
        od.set(ObjectAddr::new(0x1A00, 0), Value::U8(3)).unwrap();
        assert_eq!(
            mapping(&od, Direction::Transmit, 1),
            Err(OdError::PdoTooLong)
        );
        od.set(ObjectAddr::new(0x1A00, 0), Value::U8(9)).unwrap();
        assert_eq!(
            mapping(&od, Direction::Transmit, 1),
            Err(OdError::PdoTooLong)
        );
    }
}
