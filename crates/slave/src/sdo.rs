//! Expedited SDO server over an [`ObjectDictionary`](crate::od::ObjectDictionary).
//!
//! The checks run in the order a client can act on: object and sub-index exist, access
//! rights, NMT state, data length, then the dictionary's own value checks.

use protocol::heartbeat::NmtState;
use protocol::od::ObjectAddr;
use protocol::sdo::{AbortCode, SdoData, SdoRequest, SdoResponse};

use crate::od::{ObjectDictionary, OdError, Value, type_size};

impl From<OdError> for AbortCode {
    fn from(error: OdError) -> AbortCode {
        AbortCode(error.abort_code())
    }
}

/// Read an object for an SDO upload.
///
/// # Errors
/// Unknown object or sub-index, [`OdError::WriteOnly`].
pub fn upload(od: &impl ObjectDictionary, addr: ObjectAddr) -> Result<SdoData, OdError> {
    let info = od.info(addr)?;
    if !info.access.readable() {
        return Err(OdError::WriteOnly);
    }
    let (bytes, len) = od.read(addr)?.to_le_bytes();
    SdoData::from_slice(&bytes[..len]).ok_or(OdError::DataType)
}

/// Check an SDO download against the object and decode its value, without writing it.
///
/// Data without a size indication is taken as the object's size (its first bytes).
///
/// # Errors
/// Unknown object or sub-index, [`OdError::ReadOnly`] (for constants too),
/// [`OdError::DeviceState`] for a pre-operational-only object outside pre-operational,
/// [`OdError::LengthMismatch`].
pub fn decode_download(
    od: &impl ObjectDictionary,
    state: NmtState,
    addr: ObjectAddr,
    data: &SdoData,
) -> Result<Value, OdError> {
    let info = od.info(addr)?;
    if !info.access.writable() {
        return Err(OdError::ReadOnly);
    }
    if info.pre_operational_only && state != NmtState::PreOperational {
        return Err(OdError::DeviceState);
    }
    let size = type_size(info.data_type).ok_or(OdError::DataType)?;
    let bytes = match data.size() {
        Some(indicated) if usize::from(indicated) != size => return Err(OdError::LengthMismatch),
        Some(_) => data.as_bytes(),
        None => &data.as_bytes()[..size],
    };
    Value::from_le_bytes(info.data_type, bytes)
}

/// Check and perform an SDO download.
///
/// # Errors
/// As [`decode_download`] and [`ObjectDictionary::write`].
pub fn download(
    od: &mut impl ObjectDictionary,
    state: NmtState,
    addr: ObjectAddr,
    data: &SdoData,
) -> Result<Value, OdError> {
    let value = decode_download(od, state, addr, data)?;
    od.write(addr, value)?;
    Ok(value)
}

/// Answer one request. Returns the response (`None` for a client abort, which gets none)
/// and the object written, if the request wrote one.
pub fn serve(
    od: &mut impl ObjectDictionary,
    state: NmtState,
    request: &SdoRequest,
) -> (Option<SdoResponse>, Option<ObjectAddr>) {
    match *request {
        SdoRequest::Upload { addr } => (
            Some(match upload(od, addr) {
                Ok(data) => SdoResponse::Upload { addr, data },
                Err(e) => SdoResponse::Abort {
                    addr,
                    code: e.into(),
                },
            }),
            None,
        ),
        SdoRequest::Download { addr, data } => match download(od, state, addr, &data) {
            Ok(_) => (Some(SdoResponse::DownloadAck { addr }), Some(addr)),
            Err(e) => (
                Some(SdoResponse::Abort {
                    addr,
                    code: e.into(),
                }),
                None,
            ),
        },
        SdoRequest::Abort { .. } => (None, None),
        SdoRequest::Unsupported { .. } => (request.unsupported_abort(), None),
    }
}

#[cfg(test)]
mod test {
    use super::*;
    use crate::od::{Dictionary, Entry};
    use protocol::od::Access;

    const RO: ObjectAddr = ObjectAddr::new(0x1000, 0);
    const RW: ObjectAddr = ObjectAddr::new(0x1017, 0);
    const WO: ObjectAddr = ObjectAddr::new(0x2000, 0);
    const CONST: ObjectAddr = ObjectAddr::new(0x2001, 0);
    const MAPPING: ObjectAddr = ObjectAddr::new(0x1A00, 1);
    const RANGED: ObjectAddr = ObjectAddr::new(0x2002, 0);
    const SIGNED: ObjectAddr = ObjectAddr::new(0x2003, 0);

    fn od() -> Dictionary {
        let mut od = Dictionary::new();
        od.insert(RO, Entry::ro(Value::U32(0x0002_0196)))
            .insert(RW, Entry::rw(Value::U16(100)))
            .insert(WO, Entry::new(Access::WriteOnly, Value::U8(0)))
            .insert(CONST, Entry::constant(Value::U8(7)))
            .insert(MAPPING, Entry::rw(Value::U32(0)).pre_operational_only())
            .insert(RANGED, Entry::rw(Value::I16(0)).range(-10.0, 10.0))
            .insert(SIGNED, Entry::rw(Value::I8(0)));
        od
    }

    fn abort(addr: ObjectAddr, code: u32) -> (Option<SdoResponse>, Option<ObjectAddr>) {
        (
            Some(SdoResponse::Abort {
                addr,
                code: AbortCode(code),
            }),
            None,
        )
    }

    fn up(addr: ObjectAddr) -> SdoRequest {
        SdoRequest::Upload { addr }
    }

    fn down(addr: ObjectAddr, data: SdoData) -> SdoRequest {
        SdoRequest::Download { addr, data }
    }

    const PRE_OP: NmtState = NmtState::PreOperational;
    const OP: NmtState = NmtState::Operational;

    #[test]
    fn upload_values() {
        let mut od = od();
        assert_eq!(
            serve(&mut od, OP, &up(RO)),
            (
                Some(SdoResponse::Upload {
                    addr: RO,
                    data: SdoData::u32(0x0002_0196)
                }),
                None
            )
        );
        assert_eq!(
            serve(&mut od, PRE_OP, &up(RW)).0,
            Some(SdoResponse::Upload {
                addr: RW,
                data: SdoData::u16(100)
            })
        );
    }

    #[test]
    fn download_sized_and_unsized() {
        let mut od = od();
        assert_eq!(
            serve(&mut od, OP, &down(RW, SdoData::u16(250))),
            (Some(SdoResponse::DownloadAck { addr: RW }), Some(RW))
        );
        assert_eq!(od.get(RW), Some(Value::U16(250)));
        // e = 1, s = 0: the server takes the object's two bytes.
        assert_eq!(
            serve(
                &mut od,
                OP,
                &down(RW, SdoData::without_size([0x2C, 0x01, 0xAA, 0xBB]))
            )
            .0,
            Some(SdoResponse::DownloadAck { addr: RW })
        );
        assert_eq!(od.get(RW), Some(Value::U16(300)));
        serve(&mut od, OP, &down(SIGNED, SdoData::i8(-3)));
        assert_eq!(od.get(SIGNED), Some(Value::I8(-3)));
    }

    #[test]
    fn abort_codes() {
        let mut od = od();
        assert_eq!(
            serve(&mut od, OP, &up(ObjectAddr::new(0x1234, 0))),
            abort(ObjectAddr::new(0x1234, 0), 0x0602_0000)
        );
        assert_eq!(
            serve(&mut od, OP, &up(ObjectAddr::new(0x1000, 1))),
            abort(ObjectAddr::new(0x1000, 1), 0x0609_0011)
        );
        assert_eq!(
            serve(&mut od, OP, &down(RW, SdoData::u32(5))),
            abort(RW, 0x0607_0010)
        );
        assert_eq!(
            serve(&mut od, OP, &down(RW, SdoData::u8(5))),
            abort(RW, 0x0607_0010)
        );
        assert_eq!(
            serve(&mut od, OP, &down(RO, SdoData::u32(5))),
            abort(RO, 0x0601_0002)
        );
        assert_eq!(
            serve(&mut od, OP, &down(CONST, SdoData::u8(5))),
            abort(CONST, 0x0601_0002)
        );
        assert_eq!(serve(&mut od, OP, &up(WO)), abort(WO, 0x0601_0001));
        assert_eq!(
            serve(&mut od, OP, &down(RANGED, SdoData::i16(11))),
            abort(RANGED, 0x0609_0030)
        );
        assert_eq!(
            serve(&mut od, OP, &down(MAPPING, SdoData::u32(0x6004_0020))),
            abort(MAPPING, 0x0800_0022)
        );
        assert_eq!(
            serve(&mut od, PRE_OP, &down(MAPPING, SdoData::u32(0x6004_0020))).0,
            Some(SdoResponse::DownloadAck { addr: MAPPING })
        );
        let segmented = SdoRequest::Unsupported { ccs: 0, addr: RO };
        assert_eq!(serve(&mut od, OP, &segmented), abort(RO, 0x0504_0001));
        // Nothing was written by the refused requests.
        assert_eq!(od.get(RW), Some(Value::U16(100)));
        assert_eq!(od.get(RANGED), Some(Value::I16(0)));
    }

    #[test]
    fn client_abort_gets_no_answer() {
        let mut od = od();
        let request = SdoRequest::Abort {
            addr: RW,
            code: AbortCode::TIMEOUT,
        };
        assert_eq!(serve(&mut od, OP, &request), (None, None));
    }
}
