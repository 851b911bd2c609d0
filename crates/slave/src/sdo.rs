//! The SDO server over an [`ObjectDictionary`](crate::od::ObjectDictionary): expedited and
//! segmented upload and download, with the standard abort codes.
//!
//! The checks run in the order a client can act on: object and sub-index exist, access
//! rights, NMT state, data length, then the dictionary's own value checks.
//!
//! [`Server`] holds the one transfer a server runs at a time (CiA 301: one SDO channel, one
//! transfer). A new initiate request ends the transfer in progress and starts its own. A
//! segmented transfer whose client stays silent for [`SERVER_TIMEOUT`] is aborted with
//! 0x0504_0000 by [`Server::poll`], which the slave runs no later than
//! [`Server::deadline`]: time is an argument here as everywhere in the crate.
//!
//! | client breaks the protocol | abort |
//! |---|---|
//! | segment with the wrong toggle bit | 0x0503_0000 |
//! | silent mid-transfer | 0x0504_0000 |
//! | unknown command, a segment with no transfer in progress or of the other direction | 0x0504_0001 |
//! | more bytes than indicated / fewer than indicated | 0x0607_0012 / 0x0607_0013 |
//! | a scalar's bytes not its size | 0x0607_0010 |
//! | a byte string longer than its object holds | 0x0607_0012 |

use std::time::Duration;

use protocol::heartbeat::NmtState;
use protocol::od::ObjectAddr;
use protocol::sdo::{AbortCode, ClientCommand, SdoData, SegmentData, ServerCommand};

use crate::od::{EntryInfo, ObjectDictionary, OdError, Value, type_size};

impl From<OdError> for AbortCode {
    fn from(error: OdError) -> AbortCode {
        AbortCode(error.abort_code())
    }
}

/// How long a server waits for the next request of a segmented transfer before it aborts.
pub const SERVER_TIMEOUT: Duration = Duration::from_secs(1);

/// Read a scalar object for an expedited SDO upload.
///
/// # Errors
/// Unknown object or sub-index, [`OdError::WriteOnly`], [`OdError::DataType`] for a byte
/// string.
pub fn upload(od: &impl ObjectDictionary, addr: ObjectAddr) -> Result<SdoData, OdError> {
    let info = readable(od, addr)?;
    if info.data_type.is_bytes() {
        return Err(OdError::DataType);
    }
    let (bytes, len) = od.read(addr)?.to_le_bytes();
    SdoData::from_slice(&bytes[..len]).ok_or(OdError::DataType)
}

fn readable(od: &impl ObjectDictionary, addr: ObjectAddr) -> Result<EntryInfo, OdError> {
    let info = od.info(addr)?;
    if !info.access.readable() {
        return Err(OdError::WriteOnly);
    }
    Ok(info)
}

/// Check that a download may write `addr` in NMT state `state`.
///
/// # Errors
/// Unknown object or sub-index, [`OdError::ReadOnly`] (for constants too),
/// [`OdError::DeviceState`] for a pre-operational-only object outside pre-operational.
pub fn writable(
    od: &impl ObjectDictionary,
    state: NmtState,
    addr: ObjectAddr,
) -> Result<EntryInfo, OdError> {
    let info = od.info(addr)?;
    if !info.access.writable() {
        return Err(OdError::ReadOnly);
    }
    if info.pre_operational_only && state != NmtState::PreOperational {
        return Err(OdError::DeviceState);
    }
    Ok(info)
}

/// Check an expedited SDO download of a scalar object and decode its value, without
/// writing it.
///
/// Data without a size indication is taken as the object's size (its first bytes).
///
/// # Errors
/// As [`writable`], [`OdError::LengthMismatch`], [`OdError::DataType`] for a byte string.
pub fn decode_download(
    od: &impl ObjectDictionary,
    state: NmtState,
    addr: ObjectAddr,
    data: &SdoData,
) -> Result<Value, OdError> {
    let info = writable(od, state, addr)?;
    let size = type_size(info.data_type).ok_or(OdError::DataType)?;
    let bytes = match data.size() {
        Some(indicated) if usize::from(indicated) != size => return Err(OdError::LengthMismatch),
        Some(_) => data.as_bytes(),
        None => &data.as_bytes()[..size],
    };
    Value::from_le_bytes(info.data_type, bytes)
}

/// A check a device adds to every scalar download before it is written (e.g. the heartbeat
/// consumer's "one entry per node"); it sees the dictionary as it is before the write.
pub trait WriteCheck<D: ?Sized> {
    /// Accept or refuse writing `value` into `addr`.
    ///
    /// # Errors
    /// The reason to abort with.
    fn check(&self, od: &D, addr: ObjectAddr, value: Value) -> Result<(), OdError>;
}

/// No check beyond the dictionary's own.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoCheck;

impl<D: ?Sized> WriteCheck<D> for NoCheck {
    fn check(&self, _: &D, _: ObjectAddr, _: Value) -> Result<(), OdError> {
        Ok(())
    }
}

/// Store the whole value of a download: the bytes of a byte string, or a scalar of exactly
/// its size.
fn store<D: ObjectDictionary>(
    od: &mut D,
    info: EntryInfo,
    addr: ObjectAddr,
    bytes: &[u8],
    check: &impl WriteCheck<D>,
) -> Result<(), OdError> {
    if info.data_type.is_bytes() {
        return od.write_bytes(addr, bytes);
    }
    let value = Value::from_le_bytes(info.data_type, bytes)?;
    check.check(od, addr, value)?;
    od.write(addr, value)
}

/// A segmented transfer in progress.
#[derive(Debug, Clone, PartialEq, Eq)]
enum Transfer {
    Download {
        addr: ObjectAddr,
        size: Option<u32>,
        received: Vec<u8>,
        /// The toggle bit the next segment must carry.
        toggle: bool,
        deadline: Duration,
    },
    Upload {
        addr: ObjectAddr,
        data: Vec<u8>,
        sent: usize,
        /// The toggle bit the next request must carry.
        toggle: bool,
        deadline: Duration,
    },
}

impl Transfer {
    fn addr(&self) -> ObjectAddr {
        match self {
            Transfer::Download { addr, .. } | Transfer::Upload { addr, .. } => *addr,
        }
    }

    fn deadline(&self) -> Duration {
        match self {
            Transfer::Download { deadline, .. } | Transfer::Upload { deadline, .. } => *deadline,
        }
    }
}

/// What one request produced.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Served {
    /// The response to send (`None` for a client abort, which gets none).
    pub response: Option<ServerCommand>,
    /// The object the request completed a write of.
    pub written: Option<ObjectAddr>,
}

impl Served {
    fn respond(response: ServerCommand) -> Served {
        Served {
            response: Some(response),
            written: None,
        }
    }

    fn abort(addr: ObjectAddr, code: impl Into<AbortCode>) -> Served {
        Served::respond(ServerCommand::Abort {
            addr,
            code: code.into(),
        })
    }
}

/// The SDO server of one node: at most one segmented transfer at a time. Pure: time is an
/// argument.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Server {
    transfer: Option<Transfer>,
    timeout: Duration,
}

impl Default for Server {
    fn default() -> Server {
        Server::new(SERVER_TIMEOUT)
    }
}

impl Server {
    /// A server that aborts a segmented transfer after `timeout` without a request.
    pub fn new(timeout: Duration) -> Server {
        Server {
            transfer: None,
            timeout,
        }
    }

    /// True while a segmented transfer is in progress.
    pub fn busy(&self) -> bool {
        self.transfer.is_some()
    }

    /// When [`Server::poll`] must next run: the timeout of the transfer in progress.
    pub fn deadline(&self) -> Option<Duration> {
        self.transfer.as_ref().map(Transfer::deadline)
    }

    /// Drop the transfer in progress without a word (NMT reset, or SDO no longer allowed).
    pub fn cancel(&mut self) {
        self.transfer = None;
    }

    /// Abort the transfer in progress if its client stayed silent past its deadline: the
    /// abort (0x0504_0000) to send.
    pub fn poll(&mut self, now: Duration) -> Option<ServerCommand> {
        let transfer = self.transfer.take_if(|t| now > t.deadline())?;
        Some(ServerCommand::Abort {
            addr: transfer.addr(),
            code: AbortCode::TIMEOUT,
        })
    }

    /// Answer one request at `now` in NMT state `state`; `check` sees every scalar value
    /// before it is written.
    pub fn serve<D: ObjectDictionary>(
        &mut self,
        od: &mut D,
        state: NmtState,
        now: Duration,
        command: ClientCommand,
        check: &impl WriteCheck<D>,
    ) -> Served {
        let deadline = now + self.timeout;
        match command {
            ClientCommand::InitiateUpload { addr } => {
                self.transfer = None;
                self.initiate_upload(od, addr, deadline)
            }
            ClientCommand::ExpeditedDownload { addr, data } => {
                self.transfer = None;
                let result = writable(od, state, addr).and_then(|info| {
                    let bytes = match (type_size(info.data_type), data.size()) {
                        // e = 1, s = 0: the object's size, or all four bytes of a string.
                        (Some(size), None) => &data.as_bytes()[..size],
                        (Some(size), Some(indicated)) if usize::from(indicated) != size => {
                            return Err(OdError::LengthMismatch);
                        }
                        _ => data.as_bytes(),
                    };
                    store(od, info, addr, bytes, check)
                });
                match result {
                    Ok(()) => Served {
                        response: Some(ServerCommand::InitiateDownload { addr }),
                        written: Some(addr),
                    },
                    Err(e) => Served::abort(addr, e),
                }
            }
            ClientCommand::InitiateDownload { addr, size } => {
                self.transfer = None;
                let info = match writable(od, state, addr) {
                    Ok(info) => info,
                    Err(e) => return Served::abort(addr, e),
                };
                let scalar_size = type_size(info.data_type);
                if let (Some(expected), Some(size)) = (scalar_size, size) {
                    if u32::try_from(expected) != Ok(size) {
                        return Served::abort(addr, OdError::LengthMismatch);
                    }
                }
                // The buffer grows with the data; an indicated size only sizes it up front,
                // within reason.
                let capacity = size.map_or(0, |s| s.min(1024) as usize);
                self.transfer = Some(Transfer::Download {
                    addr,
                    size,
                    received: Vec::with_capacity(capacity),
                    toggle: false,
                    deadline,
                });
                Served::respond(ServerCommand::InitiateDownload { addr })
            }
            ClientCommand::DownloadSegment { toggle, data, last } => {
                self.download_segment(od, state, toggle, data, last, deadline, check)
            }
            ClientCommand::UploadSegment { toggle } => self.upload_segment(toggle, deadline),
            ClientCommand::Abort { .. } => {
                self.transfer = None;
                Served {
                    response: None,
                    written: None,
                }
            }
            ClientCommand::Unsupported { addr, .. } => {
                self.transfer = None;
                Served::abort(addr, AbortCode::UNKNOWN_COMMAND)
            }
        }
    }

    fn initiate_upload(
        &mut self,
        od: &impl ObjectDictionary,
        addr: ObjectAddr,
        deadline: Duration,
    ) -> Served {
        let info = match readable(od, addr) {
            Ok(info) => info,
            Err(e) => return Served::abort(addr, e),
        };
        if !info.data_type.is_bytes() {
            return match upload(od, addr) {
                Ok(data) => Served::respond(ServerCommand::ExpeditedUpload { addr, data }),
                Err(e) => Served::abort(addr, e),
            };
        }
        let bytes = match od.read_bytes(addr) {
            Ok(bytes) => bytes,
            Err(e) => return Served::abort(addr, e),
        };
        if let Some(data) = SdoData::from_slice(bytes) {
            return Served::respond(ServerCommand::ExpeditedUpload { addr, data });
        }
        let Ok(size) = u32::try_from(bytes.len()) else {
            return Served::abort(addr, AbortCode::OUT_OF_MEMORY);
        };
        self.transfer = Some(Transfer::Upload {
            addr,
            data: bytes.to_vec(),
            sent: 0,
            toggle: false,
            deadline,
        });
        Served::respond(ServerCommand::InitiateUpload {
            addr,
            size: Some(size),
        })
    }

    /// End the transfer and abort it, or answer a segment that belongs to no transfer.
    fn abort_transfer(&mut self, code: AbortCode) -> Served {
        let addr = self
            .transfer
            .take()
            .map_or(ObjectAddr::new(0, 0), |t| t.addr());
        Served::abort(addr, code)
    }

    #[allow(clippy::too_many_arguments)]
    fn download_segment<D: ObjectDictionary>(
        &mut self,
        od: &mut D,
        state: NmtState,
        toggle: bool,
        data: SegmentData,
        last: bool,
        deadline: Duration,
        check: &impl WriteCheck<D>,
    ) -> Served {
        let Some(Transfer::Download {
            addr,
            size,
            received,
            toggle: expected,
            deadline: due,
        }) = &mut self.transfer
        else {
            return self.abort_transfer(AbortCode::UNKNOWN_COMMAND);
        };
        if toggle != *expected {
            return self.abort_transfer(AbortCode::TOGGLE_BIT);
        }
        received.extend_from_slice(data.as_bytes());
        let count = received.len() as u64;
        if size.is_some_and(|s| count > u64::from(s)) {
            return self.abort_transfer(AbortCode::LENGTH_TOO_HIGH);
        }
        if !last {
            *expected = !toggle;
            *due = deadline;
            return Served::respond(ServerCommand::DownloadSegment { toggle });
        }
        if size.is_some_and(|s| count < u64::from(s)) {
            return self.abort_transfer(AbortCode::LENGTH_TOO_LOW);
        }
        let addr = *addr;
        let Some(Transfer::Download { received, .. }) = self.transfer.take() else {
            return Served::abort(addr, AbortCode::GENERAL);
        };
        // The object may have changed rights or state since the initiate request.
        let result = writable(od, state, addr).and_then(|info| {
            if type_size(info.data_type).is_some_and(|s| s != received.len()) {
                return Err(OdError::LengthMismatch);
            }
            store(od, info, addr, &received, check)
        });
        match result {
            Ok(()) => Served {
                response: Some(ServerCommand::DownloadSegment { toggle }),
                written: Some(addr),
            },
            Err(e) => Served::abort(addr, e),
        }
    }

    fn upload_segment(&mut self, toggle: bool, deadline: Duration) -> Served {
        let Some(Transfer::Upload {
            data,
            sent,
            toggle: expected,
            deadline: due,
            ..
        }) = &mut self.transfer
        else {
            return self.abort_transfer(AbortCode::UNKNOWN_COMMAND);
        };
        if toggle != *expected {
            return self.abort_transfer(AbortCode::TOGGLE_BIT);
        }
        let (segment, last) = SegmentData::next_of(data, sent);
        *expected = !toggle;
        *due = deadline;
        if last {
            self.transfer = None;
        }
        Served::respond(ServerCommand::UploadSegment {
            toggle,
            data: segment,
            last,
        })
    }
}

#[cfg(test)]
mod test {
    use super::*;
    use crate::od::{Dictionary, Entry};
    use protocol::od::Access;
    use protocol::sdo::{SdoRequest, SdoResponse};

    /// Serve one expedited request with a fresh server, in the expedited subset's terms.
    fn serve(
        od: &mut Dictionary,
        state: NmtState,
        request: &SdoRequest,
    ) -> (Option<SdoResponse>, Option<ObjectAddr>) {
        let served = Server::default().serve(
            od,
            state,
            Duration::ZERO,
            ClientCommand::from(*request),
            &NoCheck,
        );
        let response = served
            .response
            .map(|r| SdoResponse::from_bytes(&r.to_bytes()).unwrap());
        (response, served.written)
    }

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
