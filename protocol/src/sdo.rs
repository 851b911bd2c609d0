//! SDO (COB-ID 0x600 + node requests, 0x580 + node responses): the expedited and segmented
//! protocols, abort codes, and (with `std`) a client transfer state machine ([`client`]).
//!
//! Wire format (CiA 301 §7.2.4.3): always 8 bytes. Byte 0 is the command specifier (client
//! `ccs` or server `scs` in bits 7..5). Initiate commands then carry `n`, `e`, `s` in bits
//! 3..0 and the multiplexer in bytes 1..3 (index u16 LE, sub-index u8), with the data, the
//! size or the abort code (u32 LE) in bytes 4..8. Segment commands carry the toggle bit `t`
//! (bit 4), `n` (bits 3..1) and `c` (bit 0, last segment) and up to 7 data bytes in 1..8.
//!
//! | ccs | client command | scs | server command |
//! |---|---|---|---|
//! | 1 | initiate download (expedited or segmented) | 3 | initiate download response |
//! | 0 | download segment | 1 | download segment response |
//! | 2 | initiate upload | 2 | initiate upload response (expedited or segmented) |
//! | 3 | upload segment request | 0 | upload segment response |
//! | 4 | abort | 4 | abort |
//! | 5, 6, 7 | block transfers, invalid | 5, 6, 7 | block transfers, invalid |
//!
//! [`ClientCommand`] and [`ServerCommand`] represent every command of the two protocols;
//! [`SdoRequest`] and [`SdoResponse`] are their expedited subsets, where the segmented forms
//! parse to `Unsupported`. Block transfers are not implemented: they parse to `Unsupported`,
//! which a server answers with [`AbortCode::UNKNOWN_COMMAND`] (see
//! [`SdoRequest::unsupported_abort`]).

use core::fmt;

use embedded_can::Frame;

use crate::error::{Error, expect_len};
use crate::frame;
use crate::id::{CobId, FunctionCode, NodeId};
use crate::od::{Index, ObjectAddr};

#[cfg(feature = "std")]
pub mod client;
#[cfg(all(feature = "std", any(test, feature = "scripted")))]
pub mod scripted;

mod field {
    use core::ops::Range;
    pub const COMMAND: usize = 0;
    pub const INDEX: Range<usize> = 1..3;
    pub const SUB: usize = 3;
    pub const DATA: Range<usize> = 4..8;
    pub const SEGMENT: Range<usize> = 1..8;
}

/// Payload length of every SDO frame.
pub const LEN: usize = 8;

/// Client command specifiers (bits 7..5 of byte 0 of a request).
pub mod ccs {
    /// Download segment.
    pub const DOWNLOAD_SEGMENT: u8 = 0;
    /// Initiate download.
    pub const INITIATE_DOWNLOAD: u8 = 1;
    /// Initiate upload.
    pub const INITIATE_UPLOAD: u8 = 2;
    /// Upload segment.
    pub const UPLOAD_SEGMENT: u8 = 3;
    /// Abort transfer.
    pub const ABORT: u8 = 4;
    /// Block upload.
    pub const BLOCK_UPLOAD: u8 = 5;
    /// Block download.
    pub const BLOCK_DOWNLOAD: u8 = 6;
}

/// Server command specifiers (bits 7..5 of byte 0 of a response).
pub mod scs {
    /// Upload segment response.
    pub const UPLOAD_SEGMENT: u8 = 0;
    /// Download segment response.
    pub const DOWNLOAD_SEGMENT: u8 = 1;
    /// Initiate upload response.
    pub const INITIATE_UPLOAD: u8 = 2;
    /// Initiate download response.
    pub const INITIATE_DOWNLOAD: u8 = 3;
    /// Abort transfer.
    pub const ABORT: u8 = 4;
    /// Block download response.
    pub const BLOCK_DOWNLOAD: u8 = 5;
    /// Block upload response.
    pub const BLOCK_UPLOAD: u8 = 6;
}

/// An SDO abort code (CiA 301 table 22).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(transparent))]
pub struct AbortCode(pub u32);

impl AbortCode {
    /// Toggle bit not alternated.
    pub const TOGGLE_BIT: AbortCode = AbortCode(0x0503_0000);
    /// SDO protocol timed out.
    pub const TIMEOUT: AbortCode = AbortCode(0x0504_0000);
    /// Client/server command specifier not valid or unknown.
    pub const UNKNOWN_COMMAND: AbortCode = AbortCode(0x0504_0001);
    /// Invalid block size (block mode only).
    pub const INVALID_BLOCK_SIZE: AbortCode = AbortCode(0x0504_0002);
    /// Invalid sequence number (block mode only).
    pub const INVALID_SEQUENCE: AbortCode = AbortCode(0x0504_0003);
    /// CRC error (block mode only).
    pub const CRC_ERROR: AbortCode = AbortCode(0x0504_0004);
    /// Out of memory.
    pub const OUT_OF_MEMORY: AbortCode = AbortCode(0x0504_0005);
    /// Unsupported access to an object.
    pub const UNSUPPORTED_ACCESS: AbortCode = AbortCode(0x0601_0000);
    /// Attempt to read a write-only object.
    pub const WRITE_ONLY: AbortCode = AbortCode(0x0601_0001);
    /// Attempt to write a read-only object.
    pub const READ_ONLY: AbortCode = AbortCode(0x0601_0002);
    /// Object does not exist in the object dictionary.
    pub const OBJECT_DOES_NOT_EXIST: AbortCode = AbortCode(0x0602_0000);
    /// Object cannot be mapped to the PDO.
    pub const CANNOT_BE_MAPPED: AbortCode = AbortCode(0x0604_0041);
    /// The number and length of the objects to be mapped would exceed the PDO length.
    pub const PDO_LENGTH_EXCEEDED: AbortCode = AbortCode(0x0604_0042);
    /// General parameter incompatibility.
    pub const GENERAL_INCOMPATIBILITY: AbortCode = AbortCode(0x0604_0043);
    /// General internal incompatibility in the device.
    pub const INTERNAL_INCOMPATIBILITY: AbortCode = AbortCode(0x0604_0047);
    /// Access failed due to a hardware error.
    pub const HARDWARE: AbortCode = AbortCode(0x0606_0000);
    /// Data type does not match, length of service parameter does not match.
    pub const LENGTH_MISMATCH: AbortCode = AbortCode(0x0607_0010);
    /// Data type does not match, length of service parameter too high.
    pub const LENGTH_TOO_HIGH: AbortCode = AbortCode(0x0607_0012);
    /// Data type does not match, length of service parameter too low.
    pub const LENGTH_TOO_LOW: AbortCode = AbortCode(0x0607_0013);
    /// Sub-index does not exist.
    pub const SUBINDEX_DOES_NOT_EXIST: AbortCode = AbortCode(0x0609_0011);
    /// Invalid value for parameter (download only).
    pub const INVALID_VALUE: AbortCode = AbortCode(0x0609_0030);
    /// Value of parameter written too high (download only).
    pub const VALUE_TOO_HIGH: AbortCode = AbortCode(0x0609_0031);
    /// Value of parameter written too low (download only).
    pub const VALUE_TOO_LOW: AbortCode = AbortCode(0x0609_0032);
    /// Maximum value is less than minimum value.
    pub const MAX_LESS_THAN_MIN: AbortCode = AbortCode(0x0609_0036);
    /// Resource not available: SDO connection.
    pub const RESOURCE_NOT_AVAILABLE: AbortCode = AbortCode(0x060A_0023);
    /// General error.
    pub const GENERAL: AbortCode = AbortCode(0x0800_0000);
    /// Data cannot be transferred or stored to the application.
    pub const CANNOT_BE_STORED: AbortCode = AbortCode(0x0800_0020);
    /// Data cannot be transferred or stored because of local control.
    pub const LOCAL_CONTROL: AbortCode = AbortCode(0x0800_0021);
    /// Data cannot be transferred or stored because of the present device state.
    pub const DEVICE_STATE: AbortCode = AbortCode(0x0800_0022);
    /// Object dictionary dynamic generation fails or no object dictionary is present.
    pub const NO_OBJECT_DICTIONARY: AbortCode = AbortCode(0x0800_0023);
    /// No data available.
    pub const NO_DATA: AbortCode = AbortCode(0x0800_0024);

    /// Return the standard description, or `None` for a code not in CiA 301 table 22.
    pub const fn description(self) -> Option<&'static str> {
        Some(match self {
            AbortCode::TOGGLE_BIT => "toggle bit not alternated",
            AbortCode::TIMEOUT => "SDO protocol timed out",
            AbortCode::UNKNOWN_COMMAND => "command specifier not valid or unknown",
            AbortCode::INVALID_BLOCK_SIZE => "invalid block size",
            AbortCode::INVALID_SEQUENCE => "invalid sequence number",
            AbortCode::CRC_ERROR => "CRC error",
            AbortCode::OUT_OF_MEMORY => "out of memory",
            AbortCode::UNSUPPORTED_ACCESS => "unsupported access to an object",
            AbortCode::WRITE_ONLY => "attempt to read a write-only object",
            AbortCode::READ_ONLY => "attempt to write a read-only object",
            AbortCode::OBJECT_DOES_NOT_EXIST => "object does not exist",
            AbortCode::CANNOT_BE_MAPPED => "object cannot be mapped to the PDO",
            AbortCode::PDO_LENGTH_EXCEEDED => "mapping would exceed the PDO length",
            AbortCode::GENERAL_INCOMPATIBILITY => "general parameter incompatibility",
            AbortCode::INTERNAL_INCOMPATIBILITY => "general internal incompatibility",
            AbortCode::HARDWARE => "access failed due to a hardware error",
            AbortCode::LENGTH_MISMATCH => "length of service parameter does not match",
            AbortCode::LENGTH_TOO_HIGH => "length of service parameter too high",
            AbortCode::LENGTH_TOO_LOW => "length of service parameter too low",
            AbortCode::SUBINDEX_DOES_NOT_EXIST => "sub-index does not exist",
            AbortCode::INVALID_VALUE => "invalid value for parameter",
            AbortCode::VALUE_TOO_HIGH => "value of parameter written too high",
            AbortCode::VALUE_TOO_LOW => "value of parameter written too low",
            AbortCode::MAX_LESS_THAN_MIN => "maximum value is less than minimum value",
            AbortCode::RESOURCE_NOT_AVAILABLE => "resource not available: SDO connection",
            AbortCode::GENERAL => "general error",
            AbortCode::CANNOT_BE_STORED => "data cannot be transferred or stored",
            AbortCode::LOCAL_CONTROL => "data cannot be stored because of local control",
            AbortCode::DEVICE_STATE => "data cannot be stored in the present device state",
            AbortCode::NO_OBJECT_DICTIONARY => "no object dictionary present",
            AbortCode::NO_DATA => "no data available",
            _ => return None,
        })
    }
}

impl fmt::Display for AbortCode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.description() {
            Some(text) => write!(f, "SDO abort {:#010x}: {text}", self.0),
            None => write!(f, "SDO abort {:#010x}", self.0),
        }
    }
}

impl core::error::Error for AbortCode {}

/// The data of an expedited transfer: 1..=4 bytes, or 4 bytes of unindicated size.
///
/// Bytes beyond the size are always zero, so two values compare equal exactly when they
/// carry the same data.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct SdoData {
    bytes: [u8; 4],
    /// 1..=4 when the size is indicated (`s` = 1), 0 when it is not.
    size: u8,
}

impl SdoData {
    /// Data of 1..=4 bytes with the size indicated; `None` for an empty or longer slice.
    pub fn from_slice(data: &[u8]) -> Option<SdoData> {
        if data.is_empty() || data.len() > 4 {
            return None;
        }
        let mut bytes = [0; 4];
        bytes[..data.len()].copy_from_slice(data);
        Some(SdoData {
            bytes,
            size: data.len() as u8,
        })
    }

    /// Four data bytes without a size indication (`e` = 1, `s` = 0): the server takes as many
    /// as the object needs.
    pub const fn without_size(bytes: [u8; 4]) -> SdoData {
        SdoData { bytes, size: 0 }
    }

    /// An unsigned 8-bit value.
    pub const fn u8(value: u8) -> SdoData {
        SdoData {
            bytes: [value, 0, 0, 0],
            size: 1,
        }
    }

    /// A signed 8-bit value.
    pub const fn i8(value: i8) -> SdoData {
        SdoData::u8(value as u8)
    }

    /// An unsigned 16-bit value.
    pub const fn u16(value: u16) -> SdoData {
        let b = value.to_le_bytes();
        SdoData {
            bytes: [b[0], b[1], 0, 0],
            size: 2,
        }
    }

    /// A signed 16-bit value.
    pub const fn i16(value: i16) -> SdoData {
        SdoData::u16(value as u16)
    }

    /// An unsigned 32-bit value.
    pub const fn u32(value: u32) -> SdoData {
        SdoData {
            bytes: value.to_le_bytes(),
            size: 4,
        }
    }

    /// A signed 32-bit value.
    pub const fn i32(value: i32) -> SdoData {
        SdoData::u32(value as u32)
    }

    /// A 32-bit float.
    pub fn f32(value: f32) -> SdoData {
        SdoData::u32(value.to_bits())
    }

    /// Return the indicated size (1..=4), or `None` when the size is not indicated.
    pub const fn size(&self) -> Option<u8> {
        if self.size == 0 {
            None
        } else {
            Some(self.size)
        }
    }

    /// Return the data bytes (4 when the size is not indicated).
    pub fn as_bytes(&self) -> &[u8] {
        let len = if self.size == 0 { 4 } else { self.size };
        &self.bytes[..usize::from(len)]
    }

    /// Return the four raw data bytes of the frame.
    pub const fn raw(&self) -> [u8; 4] {
        self.bytes
    }

    /// Return the first `N` bytes if the size matches `N` (or is not indicated).
    ///
    /// # Errors
    /// [`AbortCode::LENGTH_TOO_HIGH`] / [`AbortCode::LENGTH_TOO_LOW`] for another size, so a
    /// server can answer a download with a wrong size directly.
    pub fn exact<const N: usize>(&self) -> Result<[u8; N], AbortCode> {
        let len = match self.size() {
            None => N,
            Some(size) => usize::from(size),
        };
        if len > N {
            return Err(AbortCode::LENGTH_TOO_HIGH);
        }
        if len < N || N > 4 {
            return Err(AbortCode::LENGTH_TOO_LOW);
        }
        let mut out = [0; N];
        out.copy_from_slice(&self.bytes[..N]);
        Ok(out)
    }

    /// Read an unsigned 8-bit value.
    ///
    /// # Errors
    /// As [`SdoData::exact`].
    pub fn to_u8(&self) -> Result<u8, AbortCode> {
        self.exact::<1>().map(|b| b[0])
    }

    /// Read a signed 8-bit value.
    ///
    /// # Errors
    /// As [`SdoData::exact`].
    pub fn to_i8(&self) -> Result<i8, AbortCode> {
        self.exact::<1>().map(|b| b[0] as i8)
    }

    /// Read an unsigned 16-bit value.
    ///
    /// # Errors
    /// As [`SdoData::exact`].
    pub fn to_u16(&self) -> Result<u16, AbortCode> {
        self.exact::<2>().map(u16::from_le_bytes)
    }

    /// Read a signed 16-bit value.
    ///
    /// # Errors
    /// As [`SdoData::exact`].
    pub fn to_i16(&self) -> Result<i16, AbortCode> {
        self.exact::<2>().map(i16::from_le_bytes)
    }

    /// Read an unsigned 32-bit value.
    ///
    /// # Errors
    /// As [`SdoData::exact`].
    pub fn to_u32(&self) -> Result<u32, AbortCode> {
        self.exact::<4>().map(u32::from_le_bytes)
    }

    /// Read a signed 32-bit value.
    ///
    /// # Errors
    /// As [`SdoData::exact`].
    pub fn to_i32(&self) -> Result<i32, AbortCode> {
        self.exact::<4>().map(i32::from_le_bytes)
    }

    /// Read a 32-bit float.
    ///
    /// # Errors
    /// As [`SdoData::exact`].
    pub fn to_f32(&self) -> Result<f32, AbortCode> {
        self.exact::<4>().map(f32::from_le_bytes)
    }
}

/// Read 1..=4 little-endian bytes as an unsigned number, whatever width a device answered in;
/// `None` for no bytes or more than four.
pub fn widen_u32(bytes: &[u8]) -> Option<u32> {
    if bytes.is_empty() || bytes.len() > 4 {
        return None;
    }
    let mut raw = [0u8; 4];
    raw[..bytes.len()].copy_from_slice(bytes);
    Some(u32::from_le_bytes(raw))
}

/// A read/write view of an SDO payload (request or response).
///
/// After [`Packet::new_checked`] succeeds no accessor panics.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Packet<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> Packet<T> {
    /// Wrap a buffer without checking its length.
    pub const fn new_unchecked(buffer: T) -> Packet<T> {
        Packet { buffer }
    }

    /// Wrap a buffer, checking that it has exactly [`LEN`] bytes.
    ///
    /// # Errors
    /// [`Error::WrongLength`] otherwise.
    pub fn new_checked(buffer: T) -> Result<Packet<T>, Error> {
        let packet = Packet::new_unchecked(buffer);
        packet.check_len()?;
        Ok(packet)
    }

    /// Check the buffer length.
    ///
    /// # Errors
    /// [`Error::WrongLength`] unless the buffer has exactly [`LEN`] bytes.
    pub fn check_len(&self) -> Result<(), Error> {
        expect_len(self.buffer.as_ref(), LEN)
    }

    /// Return the buffer.
    pub fn into_inner(self) -> T {
        self.buffer
    }

    /// Return the raw command byte.
    pub fn command(&self) -> u8 {
        self.buffer.as_ref()[field::COMMAND]
    }

    /// Return the command specifier (bits 7..5).
    pub fn specifier(&self) -> u8 {
        self.command() >> 5
    }

    /// Return the number of bytes that do not contain data, `n` (bits 3..2).
    pub fn unused(&self) -> u8 {
        (self.command() >> 2) & 0x03
    }

    /// Return the expedited bit `e` (bit 1).
    pub fn expedited(&self) -> bool {
        self.command() & 0x02 != 0
    }

    /// Return the size-indicated bit `s` (bit 0).
    pub fn size_indicated(&self) -> bool {
        self.command() & 0x01 != 0
    }

    /// Return the multiplexer (index and sub-index).
    pub fn addr(&self) -> ObjectAddr {
        let b = self.buffer.as_ref();
        ObjectAddr {
            index: Index(u16::from_le_bytes([b[field::INDEX][0], b[field::INDEX][1]])),
            sub: b[field::SUB],
        }
    }

    /// Return the four data bytes.
    pub fn data(&self) -> [u8; 4] {
        let mut out = [0; 4];
        out.copy_from_slice(&self.buffer.as_ref()[field::DATA]);
        out
    }

    /// Return the toggle bit `t` of a segment command (bit 4).
    pub fn toggle(&self) -> bool {
        self.command() & 0x10 != 0
    }

    /// Return the number of bytes of a segment that carry no data, `n` (bits 3..1).
    pub fn segment_unused(&self) -> u8 {
        (self.command() >> 1) & 0x07
    }

    /// Return the no-more-segments bit `c` of a segment (bit 0).
    pub fn last(&self) -> bool {
        self.command() & 0x01 != 0
    }

    /// Return the seven bytes of a segment (bytes 1..8).
    pub fn segment(&self) -> [u8; 7] {
        let mut out = [0; 7];
        out.copy_from_slice(&self.buffer.as_ref()[field::SEGMENT]);
        out
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> Packet<T> {
    /// Set the raw command byte.
    pub fn set_command(&mut self, command: u8) {
        self.buffer.as_mut()[field::COMMAND] = command;
    }

    /// Set the multiplexer.
    pub fn set_addr(&mut self, addr: ObjectAddr) {
        let b = self.buffer.as_mut();
        b[field::INDEX].copy_from_slice(&addr.index.0.to_le_bytes());
        b[field::SUB] = addr.sub;
    }

    /// Set the four data bytes.
    pub fn set_data(&mut self, data: [u8; 4]) {
        self.buffer.as_mut()[field::DATA].copy_from_slice(&data);
    }

    /// Set the seven bytes of a segment.
    pub fn set_segment(&mut self, data: [u8; 7]) {
        self.buffer.as_mut()[field::SEGMENT].copy_from_slice(&data);
    }
}

/// Decode `n`, `e`, `s` and the data bytes of an expedited initiate frame.
fn expedited_data<T: AsRef<[u8]>>(packet: &Packet<T>) -> SdoData {
    let raw = packet.data();
    if packet.size_indicated() {
        let len = 4 - usize::from(packet.unused());
        let mut bytes = [0; 4];
        bytes[..len].copy_from_slice(&raw[..len]);
        SdoData {
            bytes,
            size: len as u8,
        }
    } else {
        SdoData::without_size(raw)
    }
}

/// The command byte of an expedited initiate frame with specifier `spec`.
fn expedited_command(spec: u8, data: &SdoData) -> u8 {
    match data.size() {
        Some(size) => (spec << 5) | ((4 - size) << 2) | 0x03,
        None => (spec << 5) | 0x02,
    }
}

/// A request from an SDO client to a server (COB-ID 0x600 + server node): the expedited
/// subset of [`ClientCommand`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SdoRequest {
    /// Initiate upload: read an object.
    Upload {
        /// The object to read.
        addr: ObjectAddr,
    },
    /// Initiate download, expedited: write 1..=4 bytes.
    Download {
        /// The object to write.
        addr: ObjectAddr,
        /// The value.
        data: SdoData,
    },
    /// Abort the transfer on `addr`.
    Abort {
        /// The object of the aborted transfer.
        addr: ObjectAddr,
        /// Why.
        code: AbortCode,
    },
    /// A command outside the expedited subset (segmented, block or invalid). A server that
    /// serves only expedited requests answers with [`SdoRequest::unsupported_abort`].
    Unsupported {
        /// The client command specifier, bits 7..5 of byte 0.
        ccs: u8,
        /// Bytes 1..3 read as a multiplexer (meaningless for segment commands).
        addr: ObjectAddr,
    },
}

impl SdoRequest {
    /// Parse a checked packet.
    ///
    /// # Errors
    /// As [`ClientCommand::parse`]; the segmented commands parse to
    /// [`SdoRequest::Unsupported`].
    pub fn parse<T: AsRef<[u8]> + ?Sized>(packet: &Packet<&T>) -> Result<SdoRequest, Error> {
        Ok(match ClientCommand::parse(packet)? {
            ClientCommand::InitiateUpload { addr } => SdoRequest::Upload { addr },
            ClientCommand::ExpeditedDownload { addr, data } => SdoRequest::Download { addr, data },
            ClientCommand::Abort { addr, code } => SdoRequest::Abort { addr, code },
            _ => SdoRequest::Unsupported {
                ccs: packet.specifier(),
                addr: packet.addr(),
            },
        })
    }

    /// Return the object the request refers to.
    pub const fn addr(&self) -> ObjectAddr {
        match *self {
            SdoRequest::Upload { addr }
            | SdoRequest::Download { addr, .. }
            | SdoRequest::Abort { addr, .. }
            | SdoRequest::Unsupported { addr, .. } => addr,
        }
    }

    /// Write the request into a packet of [`LEN`] bytes (unused bytes are zero).
    pub fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(&self, packet: &mut Packet<T>) {
        ClientCommand::from(*self).emit(packet);
    }

    /// The answer to an [`SdoRequest::Unsupported`] request: abort with
    /// [`AbortCode::UNKNOWN_COMMAND`]. `None` for the other requests.
    pub const fn unsupported_abort(&self) -> Option<SdoResponse> {
        match *self {
            SdoRequest::Unsupported { addr, .. } => Some(SdoResponse::Abort {
                addr,
                code: AbortCode::UNKNOWN_COMMAND,
            }),
            _ => None,
        }
    }
}

/// A response from an SDO server to its client (COB-ID 0x580 + server node): the expedited
/// subset of [`ServerCommand`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SdoResponse {
    /// Initiate upload response, expedited: the value read.
    Upload {
        /// The object read.
        addr: ObjectAddr,
        /// The value.
        data: SdoData,
    },
    /// Initiate download response: the write was accepted.
    DownloadAck {
        /// The object written.
        addr: ObjectAddr,
    },
    /// The server aborted the transfer.
    Abort {
        /// The object of the aborted transfer.
        addr: ObjectAddr,
        /// Why.
        code: AbortCode,
    },
    /// A response outside the expedited subset (segmented or block transfer, or invalid).
    Unsupported {
        /// The server command specifier, bits 7..5 of byte 0.
        scs: u8,
        /// Bytes 1..3 read as a multiplexer (meaningless for segment responses).
        addr: ObjectAddr,
    },
}

impl SdoResponse {
    /// Parse a checked packet.
    ///
    /// # Errors
    /// As [`ServerCommand::parse`]; the segmented commands parse to
    /// [`SdoResponse::Unsupported`].
    pub fn parse<T: AsRef<[u8]> + ?Sized>(packet: &Packet<&T>) -> Result<SdoResponse, Error> {
        Ok(match ServerCommand::parse(packet)? {
            ServerCommand::ExpeditedUpload { addr, data } => SdoResponse::Upload { addr, data },
            ServerCommand::InitiateDownload { addr } => SdoResponse::DownloadAck { addr },
            ServerCommand::Abort { addr, code } => SdoResponse::Abort { addr, code },
            _ => SdoResponse::Unsupported {
                scs: packet.specifier(),
                addr: packet.addr(),
            },
        })
    }

    /// Return the object the response refers to.
    pub const fn addr(&self) -> ObjectAddr {
        match *self {
            SdoResponse::Upload { addr, .. }
            | SdoResponse::DownloadAck { addr }
            | SdoResponse::Abort { addr, .. }
            | SdoResponse::Unsupported { addr, .. } => addr,
        }
    }

    /// Write the response into a packet of [`LEN`] bytes (unused bytes are zero).
    pub fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(&self, packet: &mut Packet<T>) {
        ServerCommand::from(*self).emit(packet);
    }

    /// Interpret this response as the answer to `request`, as a client does.
    ///
    /// Returns `Ok(Some(data))` for the upload of the requested object, `Ok(None)` for the
    /// acknowledgement of the requested download.
    ///
    /// # Errors
    /// [`ClientError::Aborted`] if the server aborted, [`ClientError::Mismatch`] if the
    /// response does not answer `request` (another object, or another service).
    pub fn answer_to(&self, request: &SdoRequest) -> Result<Option<SdoData>, ClientError> {
        match (*request, *self) {
            (_, SdoResponse::Abort { addr, code }) if addr == request.addr() => {
                Err(ClientError::Aborted(code))
            }
            (SdoRequest::Upload { addr }, SdoResponse::Upload { addr: got, data })
                if addr == got =>
            {
                Ok(Some(data))
            }
            (SdoRequest::Download { addr, .. }, SdoResponse::DownloadAck { addr: got })
                if addr == got =>
            {
                Ok(None)
            }
            _ => Err(ClientError::Mismatch),
        }
    }
}

/// Why an SDO client did not get the value or acknowledgement it asked for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ClientError {
    /// The server aborted the transfer.
    Aborted(AbortCode),
    /// The response answers another object or service.
    Mismatch,
}

impl fmt::Display for ClientError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ClientError::Aborted(code) => write!(f, "{code}"),
            ClientError::Mismatch => f.write_str("SDO response does not answer the request"),
        }
    }
}

impl core::error::Error for ClientError {}

/// An object dictionary an SDO server can serve expedited requests from.
pub trait ObjectDictionary {
    /// Read an object.
    ///
    /// # Errors
    /// The abort code to answer with (e.g. [`AbortCode::OBJECT_DOES_NOT_EXIST`]).
    fn read(&mut self, addr: ObjectAddr) -> Result<SdoData, AbortCode>;

    /// Write an object.
    ///
    /// # Errors
    /// The abort code to answer with (e.g. [`AbortCode::READ_ONLY`]).
    fn write(&mut self, addr: ObjectAddr, data: SdoData) -> Result<(), AbortCode>;
}

/// Answer one request as an SDO server: the response to send, or `None` for a client abort
/// (which gets no answer).
pub fn serve<D: ObjectDictionary + ?Sized>(
    dictionary: &mut D,
    request: &SdoRequest,
) -> Option<SdoResponse> {
    match *request {
        SdoRequest::Upload { addr } => Some(match dictionary.read(addr) {
            Ok(data) => SdoResponse::Upload { addr, data },
            Err(code) => SdoResponse::Abort { addr, code },
        }),
        SdoRequest::Download { addr, data } => Some(match dictionary.write(addr, data) {
            Ok(()) => SdoResponse::DownloadAck { addr },
            Err(code) => SdoResponse::Abort { addr, code },
        }),
        SdoRequest::Abort { .. } => None,
        SdoRequest::Unsupported { .. } => request.unsupported_abort(),
    }
}

/// The data of one segment: 0..=7 bytes.
///
/// Bytes beyond the length are always zero, so two values compare equal exactly when they
/// carry the same data.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct SegmentData {
    bytes: [u8; 7],
    len: u8,
}

impl SegmentData {
    /// The most data bytes a segment carries.
    pub const MAX: usize = 7;

    /// Data of 0..=7 bytes; `None` for a longer slice.
    pub fn from_slice(data: &[u8]) -> Option<SegmentData> {
        if data.len() > SegmentData::MAX {
            return None;
        }
        let mut bytes = [0; 7];
        bytes[..data.len()].copy_from_slice(data);
        Some(SegmentData {
            bytes,
            len: data.len() as u8,
        })
    }

    /// Cut the segment of `value` that starts at byte `*sent` (at most [`SegmentData::MAX`]
    /// bytes) and move `*sent` past it: the segment, and whether it is the value's last.
    pub fn next_of(value: &[u8], sent: &mut usize) -> (SegmentData, bool) {
        let start = (*sent).min(value.len());
        let end = (start + SegmentData::MAX).min(value.len());
        *sent = end;
        let segment = SegmentData::from_slice(&value[start..end]).unwrap_or_default();
        (segment, end == value.len())
    }

    /// Return the data bytes.
    pub fn as_bytes(&self) -> &[u8] {
        &self.bytes[..usize::from(self.len)]
    }

    /// Return the number of data bytes.
    pub const fn len(&self) -> usize {
        self.len as usize
    }

    /// True for a segment without data.
    pub const fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Decode `n` and the seven segment bytes of a segment frame.
    fn of_packet<T: AsRef<[u8]>>(packet: &Packet<T>) -> SegmentData {
        let len = SegmentData::MAX - usize::from(packet.segment_unused());
        let mut bytes = packet.segment();
        bytes[len..].fill(0);
        SegmentData {
            bytes,
            len: len as u8,
        }
    }

    /// The command byte of a segment frame with specifier `spec`.
    fn command(&self, spec: u8, toggle: bool, last: bool) -> u8 {
        (spec << 5) | (u8::from(toggle) << 4) | ((7 - self.len) << 1) | u8::from(last)
    }
}

/// Return the size field of a segmented initiate frame (`s` = 1), `None` without one.
fn indicated_size<T: AsRef<[u8]>>(packet: &Packet<T>) -> Option<u32> {
    packet
        .size_indicated()
        .then(|| u32::from_le_bytes(packet.data()))
}

/// Check that the bits of `mask` are clear in the command byte.
fn reserved_clear<T: AsRef<[u8]>>(packet: &Packet<T>, mask: u8) -> Result<(), Error> {
    let command = packet.command();
    if command & mask == 0 {
        Ok(())
    } else {
        Err(Error::ReservedBits(command))
    }
}

/// The shapes a command takes in either direction: CiA 301 mirrors the two, so that what a
/// client sends to download, a server sends to upload.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Shape {
    /// An initiate carrying the whole value (`e` = 1).
    Expedited {
        addr: ObjectAddr,
        data: SdoData,
    },
    /// An initiate announcing segments (`e` = 0), with the size if indicated.
    Segmented {
        addr: ObjectAddr,
        size: Option<u32>,
    },
    /// An initiate naming only the object: the upload request, the download response.
    Named {
        addr: ObjectAddr,
    },
    /// A segment of data.
    Segment {
        toggle: bool,
        data: SegmentData,
        last: bool,
    },
    /// A segment carrying only its toggle bit: the upload segment request, the download
    /// segment response.
    Toggle {
        toggle: bool,
    },
    Abort {
        addr: ObjectAddr,
        code: AbortCode,
    },
    Unsupported {
        spec: u8,
        addr: ObjectAddr,
    },
}

/// The specifier of each [`Shape`] in one direction.
struct Specifiers {
    expedited_or_segmented: u8,
    named: u8,
    segment: u8,
    toggle: u8,
}

/// A client's: it downloads with a value, uploads by naming the object.
const CLIENT: Specifiers = Specifiers {
    expedited_or_segmented: ccs::INITIATE_DOWNLOAD,
    named: ccs::INITIATE_UPLOAD,
    segment: ccs::DOWNLOAD_SEGMENT,
    toggle: ccs::UPLOAD_SEGMENT,
};

/// A server's: it answers an upload with the value, a download by naming the object.
const SERVER: Specifiers = Specifiers {
    expedited_or_segmented: scs::INITIATE_UPLOAD,
    named: scs::INITIATE_DOWNLOAD,
    segment: scs::UPLOAD_SEGMENT,
    toggle: scs::DOWNLOAD_SEGMENT,
};

impl Shape {
    /// Return the object the command names (segments name none).
    const fn addr(&self) -> Option<ObjectAddr> {
        match *self {
            Shape::Expedited { addr, .. }
            | Shape::Segmented { addr, .. }
            | Shape::Named { addr }
            | Shape::Abort { addr, .. }
            | Shape::Unsupported { addr, .. } => Some(addr),
            Shape::Segment { .. } | Shape::Toggle { .. } => None,
        }
    }

    /// Parse a checked packet of the direction `spec`.
    fn parse<T: AsRef<[u8]> + ?Sized>(
        packet: &Packet<&T>,
        spec: &Specifiers,
    ) -> Result<Shape, Error> {
        let addr = packet.addr();
        Ok(match packet.specifier() {
            s if s == spec.expedited_or_segmented => {
                reserved_clear(packet, 0x10)?;
                if packet.expedited() {
                    Shape::Expedited {
                        addr,
                        data: expedited_data(packet),
                    }
                } else {
                    Shape::Segmented {
                        addr,
                        size: indicated_size(packet),
                    }
                }
            }
            s if s == spec.named => {
                reserved_clear(packet, 0x1F)?;
                Shape::Named { addr }
            }
            s if s == spec.segment => Shape::Segment {
                toggle: packet.toggle(),
                data: SegmentData::of_packet(packet),
                last: packet.last(),
            },
            s if s == spec.toggle => {
                reserved_clear(packet, 0x0F)?;
                Shape::Toggle {
                    toggle: packet.toggle(),
                }
            }
            ccs::ABORT => {
                reserved_clear(packet, 0x1F)?;
                Shape::Abort {
                    addr,
                    code: AbortCode(u32::from_le_bytes(packet.data())),
                }
            }
            s => Shape::Unsupported { spec: s, addr },
        })
    }

    /// Write the command into a packet of [`LEN`] bytes (unused bytes are zero).
    fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(self, packet: &mut Packet<T>, spec: &Specifiers) {
        let (command, addr, data) = match self {
            Shape::Expedited { addr, data } => (
                expedited_command(spec.expedited_or_segmented, &data),
                addr,
                data.raw(),
            ),
            Shape::Segmented { addr, size } => (
                (spec.expedited_or_segmented << 5) | u8::from(size.is_some()),
                addr,
                size.unwrap_or(0).to_le_bytes(),
            ),
            Shape::Named { addr } => (spec.named << 5, addr, [0; 4]),
            Shape::Abort { addr, code } => (ccs::ABORT << 5, addr, code.0.to_le_bytes()),
            Shape::Unsupported { spec, addr } => ((spec & 0x07) << 5, addr, [0; 4]),
            Shape::Segment { toggle, data, last } => {
                packet.set_command(data.command(spec.segment, toggle, last));
                packet.set_segment(data.bytes);
                return;
            }
            Shape::Toggle { toggle } => {
                packet.set_command((spec.toggle << 5) | (u8::from(toggle) << 4));
                packet.set_segment([0; 7]);
                return;
            }
        };
        packet.set_command(command);
        packet.set_addr(addr);
        packet.set_data(data);
    }
}

/// The payload, parsing and frame methods every SDO command type shares: `$name` goes out on
/// `$cob` (`$function`) and is read and written through its `parse` and `emit`.
macro_rules! sdo_wire {
    ($name:ident, $function:ident, $cob:ident, $frames:literal, $what:literal) => {
        impl $name {
            /// Return the payload length.
            pub const fn buffer_len(&self) -> usize {
                LEN
            }

            /// Return the payload.
            pub fn to_bytes(&self) -> [u8; LEN] {
                let mut buf = [0; LEN];
                self.emit(&mut Packet::new_unchecked(&mut buf[..]));
                buf
            }

            /// Parse a payload.
            ///
            /// # Errors
            #[doc = concat!("As [`Packet::new_checked`] and [`", stringify!($name), "::parse`].")]
            pub fn from_bytes(data: &[u8]) -> Result<$name, Error> {
                $name::parse(&Packet::new_checked(data)?)
            }

            #[doc = concat!("Decode a ", $what, " frame (COB-ID ", $frames, ") into the server node and the ", $what, ".")]
            ///
            /// # Errors
            #[doc = concat!("[`Error::UnexpectedCobId`] and the errors of [`", stringify!($name), "::from_bytes`].")]
            pub fn from_frame<F: Frame>(frame: &F) -> Result<(NodeId, $name), Error> {
                let (cob, data) = frame::cob_and_data(frame)?;
                match cob.function() {
                    (FunctionCode::$function, Some(node)) => Ok((node, $name::from_bytes(data)?)),
                    _ => Err(Error::UnexpectedCobId(cob.raw())),
                }
            }

            #[doc = concat!("Build the ", $what, " frame of the server `server`.")]
            pub fn to_frame<F: Frame>(&self, server: NodeId) -> F {
                frame::classic(CobId::$cob(server), &self.to_bytes())
            }
        }
    };
}

sdo_wire!(SdoRequest, SdoRx, sdo_rx, "0x601..=0x67F", "request");
sdo_wire!(SdoResponse, SdoTx, sdo_tx, "0x581..=0x5FF", "response");
sdo_wire!(ClientCommand, SdoRx, sdo_rx, "0x601..=0x67F", "request");
sdo_wire!(ServerCommand, SdoTx, sdo_tx, "0x581..=0x5FF", "response");

/// Every command a client sends in the expedited and segmented protocols (CiA 301 §7.2.4.3).
///
/// The expedited subset is also [`SdoRequest`]; this type adds the segmented forms. Block
/// transfers and invalid specifiers parse to [`ClientCommand::Unsupported`], which a server
/// answers with [`AbortCode::UNKNOWN_COMMAND`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ClientCommand {
    /// Initiate download, expedited (`e` = 1): the whole value of 1..=4 bytes.
    ExpeditedDownload {
        /// The object to write.
        addr: ObjectAddr,
        /// The value.
        data: SdoData,
    },
    /// Initiate download, segmented (`e` = 0): the value follows in download segments.
    InitiateDownload {
        /// The object to write.
        addr: ObjectAddr,
        /// The number of bytes to come, if indicated (`s` = 1).
        size: Option<u32>,
    },
    /// Download segment.
    DownloadSegment {
        /// The toggle bit: clear in the first segment, alternating after.
        toggle: bool,
        /// The segment's bytes.
        data: SegmentData,
        /// No more segments follow (`c` = 1).
        last: bool,
    },
    /// Initiate upload: read an object.
    InitiateUpload {
        /// The object to read.
        addr: ObjectAddr,
    },
    /// Upload segment request: send the next segment.
    UploadSegment {
        /// The toggle bit: clear in the first request, alternating after.
        toggle: bool,
    },
    /// Abort the transfer on `addr`.
    Abort {
        /// The object of the aborted transfer.
        addr: ObjectAddr,
        /// Why.
        code: AbortCode,
    },
    /// A block transfer command or an invalid specifier.
    Unsupported {
        /// The client command specifier, bits 7..5 of byte 0.
        ccs: u8,
        /// Bytes 1..3 read as a multiplexer.
        addr: ObjectAddr,
    },
}

impl ClientCommand {
    /// Parse a checked packet.
    ///
    /// # Errors
    /// [`Error::ReservedBits`] if reserved bits of the command byte are set.
    pub fn parse<T: AsRef<[u8]> + ?Sized>(packet: &Packet<&T>) -> Result<ClientCommand, Error> {
        Ok(match Shape::parse(packet, &CLIENT)? {
            Shape::Expedited { addr, data } => ClientCommand::ExpeditedDownload { addr, data },
            Shape::Segmented { addr, size } => ClientCommand::InitiateDownload { addr, size },
            Shape::Named { addr } => ClientCommand::InitiateUpload { addr },
            Shape::Segment { toggle, data, last } => {
                ClientCommand::DownloadSegment { toggle, data, last }
            }
            Shape::Toggle { toggle } => ClientCommand::UploadSegment { toggle },
            Shape::Abort { addr, code } => ClientCommand::Abort { addr, code },
            Shape::Unsupported { spec, addr } => ClientCommand::Unsupported { ccs: spec, addr },
        })
    }

    /// Return the object the command names (segments name none).
    pub const fn addr(&self) -> Option<ObjectAddr> {
        self.shape().addr()
    }

    /// Write the command into a packet of [`LEN`] bytes (unused bytes are zero).
    pub fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(&self, packet: &mut Packet<T>) {
        self.shape().emit(packet, &CLIENT);
    }

    const fn shape(&self) -> Shape {
        match *self {
            ClientCommand::ExpeditedDownload { addr, data } => Shape::Expedited { addr, data },
            ClientCommand::InitiateDownload { addr, size } => Shape::Segmented { addr, size },
            ClientCommand::InitiateUpload { addr } => Shape::Named { addr },
            ClientCommand::DownloadSegment { toggle, data, last } => {
                Shape::Segment { toggle, data, last }
            }
            ClientCommand::UploadSegment { toggle } => Shape::Toggle { toggle },
            ClientCommand::Abort { addr, code } => Shape::Abort { addr, code },
            ClientCommand::Unsupported { ccs, addr } => Shape::Unsupported { spec: ccs, addr },
        }
    }
}

impl From<SdoRequest> for ClientCommand {
    fn from(request: SdoRequest) -> ClientCommand {
        match request {
            SdoRequest::Upload { addr } => ClientCommand::InitiateUpload { addr },
            SdoRequest::Download { addr, data } => ClientCommand::ExpeditedDownload { addr, data },
            SdoRequest::Abort { addr, code } => ClientCommand::Abort { addr, code },
            SdoRequest::Unsupported { ccs, addr } => ClientCommand::Unsupported { ccs, addr },
        }
    }
}

/// Every command a server sends in the expedited and segmented protocols (CiA 301 §7.2.4.3).
///
/// The expedited subset is also [`SdoResponse`]; this type adds the segmented forms.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ServerCommand {
    /// Initiate upload response, expedited (`e` = 1): the whole value of 1..=4 bytes.
    ExpeditedUpload {
        /// The object read.
        addr: ObjectAddr,
        /// The value.
        data: SdoData,
    },
    /// Initiate upload response, segmented (`e` = 0): the value follows in upload segments.
    InitiateUpload {
        /// The object read.
        addr: ObjectAddr,
        /// The number of bytes to come, if indicated (`s` = 1).
        size: Option<u32>,
    },
    /// Initiate download response: the server takes the value (whole or in segments).
    InitiateDownload {
        /// The object written.
        addr: ObjectAddr,
    },
    /// Download segment response: the segment with this toggle bit was taken.
    DownloadSegment {
        /// The toggle bit of the segment answered.
        toggle: bool,
    },
    /// Upload segment response.
    UploadSegment {
        /// The toggle bit of the request answered.
        toggle: bool,
        /// The segment's bytes.
        data: SegmentData,
        /// No more segments follow (`c` = 1).
        last: bool,
    },
    /// The server aborted the transfer.
    Abort {
        /// The object of the aborted transfer.
        addr: ObjectAddr,
        /// Why.
        code: AbortCode,
    },
    /// A block transfer response or an invalid specifier.
    Unsupported {
        /// The server command specifier, bits 7..5 of byte 0.
        scs: u8,
        /// Bytes 1..3 read as a multiplexer.
        addr: ObjectAddr,
    },
}

impl ServerCommand {
    /// Parse a checked packet.
    ///
    /// # Errors
    /// [`Error::ReservedBits`] if reserved bits of the command byte are set.
    pub fn parse<T: AsRef<[u8]> + ?Sized>(packet: &Packet<&T>) -> Result<ServerCommand, Error> {
        Ok(match Shape::parse(packet, &SERVER)? {
            Shape::Expedited { addr, data } => ServerCommand::ExpeditedUpload { addr, data },
            Shape::Segmented { addr, size } => ServerCommand::InitiateUpload { addr, size },
            Shape::Named { addr } => ServerCommand::InitiateDownload { addr },
            Shape::Segment { toggle, data, last } => {
                ServerCommand::UploadSegment { toggle, data, last }
            }
            Shape::Toggle { toggle } => ServerCommand::DownloadSegment { toggle },
            Shape::Abort { addr, code } => ServerCommand::Abort { addr, code },
            Shape::Unsupported { spec, addr } => ServerCommand::Unsupported { scs: spec, addr },
        })
    }

    /// Return the object the command names (segments name none).
    pub const fn addr(&self) -> Option<ObjectAddr> {
        self.shape().addr()
    }

    /// Write the command into a packet of [`LEN`] bytes (unused bytes are zero).
    pub fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(&self, packet: &mut Packet<T>) {
        self.shape().emit(packet, &SERVER);
    }

    const fn shape(&self) -> Shape {
        match *self {
            ServerCommand::ExpeditedUpload { addr, data } => Shape::Expedited { addr, data },
            ServerCommand::InitiateUpload { addr, size } => Shape::Segmented { addr, size },
            ServerCommand::InitiateDownload { addr } => Shape::Named { addr },
            ServerCommand::UploadSegment { toggle, data, last } => {
                Shape::Segment { toggle, data, last }
            }
            ServerCommand::DownloadSegment { toggle } => Shape::Toggle { toggle },
            ServerCommand::Abort { addr, code } => Shape::Abort { addr, code },
            ServerCommand::Unsupported { scs, addr } => Shape::Unsupported { spec: scs, addr },
        }
    }
}

impl From<SdoResponse> for ServerCommand {
    fn from(response: SdoResponse) -> ServerCommand {
        match response {
            SdoResponse::Upload { addr, data } => ServerCommand::ExpeditedUpload { addr, data },
            SdoResponse::DownloadAck { addr } => ServerCommand::InitiateDownload { addr },
            SdoResponse::Abort { addr, code } => ServerCommand::Abort { addr, code },
            SdoResponse::Unsupported { scs, addr } => ServerCommand::Unsupported { scs, addr },
        }
    }
}

#[cfg(test)]
mod test {
    use super::*;
    use crate::frame::TestFrame;
    use crate::od;
    use proptest::prelude::*;

    /// Read 0x6041:00.
    static UPLOAD_STATUSWORD: [u8; 8] = [0x40, 0x41, 0x60, 0x00, 0, 0, 0, 0];
    /// Write 0x6040:00 = 0x000F (2 bytes).
    static DOWNLOAD_CONTROLWORD: [u8; 8] = [0x2B, 0x40, 0x60, 0x00, 0x0F, 0x00, 0, 0];
    /// Write 0x1017:00 = 100 ms, 4-byte form with size (as some tools send).
    static DOWNLOAD_4: [u8; 8] = [0x23, 0x17, 0x10, 0x00, 0x64, 0x00, 0x00, 0x00];
    /// Write without size indication.
    static DOWNLOAD_UNSIZED: [u8; 8] = [0x22, 0x17, 0x10, 0x00, 0x64, 0x00, 0x00, 0x00];
    /// Upload response 0x1000:00 = 0x00020192 (CiA 402 drive, 4 bytes).
    static UPLOAD_DEVICE_TYPE: [u8; 8] = [0x43, 0x00, 0x10, 0x00, 0x92, 0x01, 0x02, 0x00];
    /// Upload response 0x1001:00 = 0x00 (1 byte).
    static UPLOAD_ERROR_REGISTER: [u8; 8] = [0x4F, 0x01, 0x10, 0x00, 0x00, 0, 0, 0];
    /// Download acknowledgement 0x6040:00.
    static DOWNLOAD_ACK: [u8; 8] = [0x60, 0x40, 0x60, 0x00, 0, 0, 0, 0];
    /// Abort 0x6041:00, read-only.
    static ABORT_READ_ONLY: [u8; 8] = [0x80, 0x41, 0x60, 0x00, 0x02, 0x00, 0x01, 0x06];
    /// Initiate segmented download (e = 0, s = 1, size 10).
    static SEGMENTED_DOWNLOAD: [u8; 8] = [0x21, 0x08, 0x10, 0x00, 0x0A, 0, 0, 0];
    /// Initiate block upload.
    static BLOCK_UPLOAD: [u8; 8] = [0xA0, 0x08, 0x10, 0x00, 0x7F, 0, 0, 0];

    /// Initiate segmented download without size indication (e = 0, s = 0).
    static SEGMENTED_DOWNLOAD_UNSIZED: [u8; 8] = [0x20, 0x08, 0x10, 0x00, 0, 0, 0, 0];
    /// Download segment, toggle 0, seven bytes, more to come.
    static DOWNLOAD_SEGMENT_FIRST: [u8; 8] = [0x00, b'p', b'e', b'n', b'd', b'u', b'l', b'u'];
    /// Download segment, toggle 1, three bytes (n = 4), the last (c = 1).
    static DOWNLOAD_SEGMENT_LAST: [u8; 8] = [0x19, b'm', b'-', b'c', 0, 0, 0, 0];
    /// Download segment response, toggle 1.
    static DOWNLOAD_SEGMENT_ACK: [u8; 8] = [0x30, 0, 0, 0, 0, 0, 0, 0];
    /// Upload segment request, toggle 1.
    static UPLOAD_SEGMENT_REQUEST: [u8; 8] = [0x70, 0, 0, 0, 0, 0, 0, 0];
    /// Initiate upload response, segmented, 27 bytes indicated (0x1008:00).
    static SEGMENTED_UPLOAD: [u8; 8] = [0x41, 0x08, 0x10, 0x00, 0x1B, 0, 0, 0];
    /// Initiate upload response, segmented, no size indicated.
    static SEGMENTED_UPLOAD_UNSIZED: [u8; 8] = [0x40, 0x08, 0x10, 0x00, 0, 0, 0, 0];
    /// Upload segment response, toggle 1, six bytes (n = 1), the last.
    static UPLOAD_SEGMENT_LAST: [u8; 8] = [0x13, b'u', b'l', b'a', b't', b'o', b'r', 0];
    /// Upload segment response, toggle 0, seven bytes, more to come.
    static UPLOAD_SEGMENT_FIRST: [u8; 8] = [0x00, b'p', b'e', b'n', b'd', b'u', b'l', b'u'];

    const DEVICE_NAME: ObjectAddr = ObjectAddr::new(0x1008, 0);

    fn segment(bytes: &[u8]) -> SegmentData {
        SegmentData::from_slice(bytes).unwrap()
    }

    /// Every new fixture with its client or server command.
    fn client_fixtures() -> [(&'static [u8; 8], ClientCommand); 6] {
        [
            (
                &SEGMENTED_DOWNLOAD,
                ClientCommand::InitiateDownload {
                    addr: DEVICE_NAME,
                    size: Some(10),
                },
            ),
            (
                &SEGMENTED_DOWNLOAD_UNSIZED,
                ClientCommand::InitiateDownload {
                    addr: DEVICE_NAME,
                    size: None,
                },
            ),
            (
                &DOWNLOAD_SEGMENT_FIRST,
                ClientCommand::DownloadSegment {
                    toggle: false,
                    data: segment(b"pendulu"),
                    last: false,
                },
            ),
            (
                &DOWNLOAD_SEGMENT_LAST,
                ClientCommand::DownloadSegment {
                    toggle: true,
                    data: segment(b"m-c"),
                    last: true,
                },
            ),
            (
                &UPLOAD_SEGMENT_REQUEST,
                ClientCommand::UploadSegment { toggle: true },
            ),
            (
                &DOWNLOAD_CONTROLWORD,
                ClientCommand::ExpeditedDownload {
                    addr: CONTROLWORD,
                    data: SdoData::u16(0x000F),
                },
            ),
        ]
    }

    fn server_fixtures() -> [(&'static [u8; 8], ServerCommand); 6] {
        [
            (
                &SEGMENTED_UPLOAD,
                ServerCommand::InitiateUpload {
                    addr: DEVICE_NAME,
                    size: Some(27),
                },
            ),
            (
                &SEGMENTED_UPLOAD_UNSIZED,
                ServerCommand::InitiateUpload {
                    addr: DEVICE_NAME,
                    size: None,
                },
            ),
            (
                &UPLOAD_SEGMENT_FIRST,
                ServerCommand::UploadSegment {
                    toggle: false,
                    data: segment(b"pendulu"),
                    last: false,
                },
            ),
            (
                &UPLOAD_SEGMENT_LAST,
                ServerCommand::UploadSegment {
                    toggle: true,
                    data: segment(b"ulator"),
                    last: true,
                },
            ),
            (
                &DOWNLOAD_SEGMENT_ACK,
                ServerCommand::DownloadSegment { toggle: true },
            ),
            (
                &DOWNLOAD_ACK,
                ServerCommand::InitiateDownload { addr: CONTROLWORD },
            ),
        ]
    }

    const STATUSWORD: ObjectAddr = od::STATUSWORD.var();
    const CONTROLWORD: ObjectAddr = od::CONTROLWORD.var();

    #[test]
    fn test_deconstruct() {
        let p = Packet::new_checked(&DOWNLOAD_CONTROLWORD[..]).unwrap();
        assert_eq!(p.specifier(), ccs::INITIATE_DOWNLOAD);
        assert_eq!(p.unused(), 2);
        assert!(p.expedited());
        assert!(p.size_indicated());
        assert_eq!(p.addr(), CONTROLWORD);
        assert_eq!(p.data(), [0x0F, 0, 0, 0]);
        let p = Packet::new_checked(&ABORT_READ_ONLY[..]).unwrap();
        assert_eq!(p.specifier(), ccs::ABORT);
        assert_eq!(u32::from_le_bytes(p.data()), 0x0601_0002);
    }

    #[test]
    fn test_construct() {
        let mut buf = [0xAA; 8];
        let mut p = Packet::new_unchecked(&mut buf[..]);
        p.set_command(0x2B);
        p.set_addr(CONTROLWORD);
        p.set_data([0x0F, 0, 0, 0]);
        assert_eq!(buf, DOWNLOAD_CONTROLWORD);
    }

    #[test]
    fn test_parse() {
        let req = |b: &[u8]| SdoRequest::from_bytes(b);
        let resp = |b: &[u8]| SdoResponse::from_bytes(b);
        assert_eq!(
            req(&UPLOAD_STATUSWORD),
            Ok(SdoRequest::Upload { addr: STATUSWORD })
        );
        assert_eq!(
            req(&DOWNLOAD_CONTROLWORD),
            Ok(SdoRequest::Download {
                addr: CONTROLWORD,
                data: SdoData::u16(0x000F)
            })
        );
        let Ok(SdoRequest::Download { data, .. }) = req(&DOWNLOAD_UNSIZED) else {
            panic!("unsized download")
        };
        assert_eq!(data.size(), None);
        assert_eq!(data.to_u16(), Ok(100));
        assert_eq!(data.to_u32(), Ok(100));
        let Ok(SdoRequest::Download { data, .. }) = req(&DOWNLOAD_4) else {
            panic!("sized download")
        };
        assert_eq!(data.to_u16(), Err(AbortCode::LENGTH_TOO_HIGH));
        assert_eq!(data.to_u32(), Ok(100));
        assert_eq!(
            resp(&UPLOAD_DEVICE_TYPE),
            Ok(SdoResponse::Upload {
                addr: od::DEVICE_TYPE.var(),
                data: SdoData::u32(0x0002_0192)
            })
        );
        assert_eq!(
            resp(&UPLOAD_ERROR_REGISTER),
            Ok(SdoResponse::Upload {
                addr: od::ERROR_REGISTER.var(),
                data: SdoData::u8(0)
            })
        );
        assert_eq!(
            resp(&DOWNLOAD_ACK),
            Ok(SdoResponse::DownloadAck { addr: CONTROLWORD })
        );
        assert_eq!(
            resp(&ABORT_READ_ONLY),
            Ok(SdoResponse::Abort {
                addr: STATUSWORD,
                code: AbortCode::READ_ONLY
            })
        );
    }

    #[test]
    fn test_emit() {
        assert_eq!(
            SdoRequest::Upload { addr: STATUSWORD }.to_bytes(),
            UPLOAD_STATUSWORD
        );
        assert_eq!(
            SdoRequest::Download {
                addr: CONTROLWORD,
                data: SdoData::u16(0x000F)
            }
            .to_bytes(),
            DOWNLOAD_CONTROLWORD
        );
        assert_eq!(
            SdoRequest::Download {
                addr: od::PRODUCER_HEARTBEAT_TIME.var(),
                data: SdoData::without_size([0x64, 0, 0, 0])
            }
            .to_bytes(),
            DOWNLOAD_UNSIZED
        );
        assert_eq!(
            SdoResponse::Upload {
                addr: od::DEVICE_TYPE.var(),
                data: SdoData::u32(0x0002_0192)
            }
            .to_bytes(),
            UPLOAD_DEVICE_TYPE
        );
        assert_eq!(
            SdoResponse::DownloadAck { addr: CONTROLWORD }.to_bytes(),
            DOWNLOAD_ACK
        );
        assert_eq!(
            SdoResponse::Abort {
                addr: STATUSWORD,
                code: AbortCode::READ_ONLY
            }
            .to_bytes(),
            ABORT_READ_ONLY
        );
    }

    #[test]
    fn unsupported_commands_get_an_abort() {
        let seg = SdoRequest::from_bytes(&SEGMENTED_DOWNLOAD).unwrap();
        assert_eq!(
            seg,
            SdoRequest::Unsupported {
                ccs: 1,
                addr: ObjectAddr::new(0x1008, 0)
            }
        );
        assert_eq!(
            seg.unsupported_abort(),
            Some(SdoResponse::Abort {
                addr: ObjectAddr::new(0x1008, 0),
                code: AbortCode::UNKNOWN_COMMAND
            })
        );
        let block = SdoRequest::from_bytes(&BLOCK_UPLOAD).unwrap();
        assert!(matches!(block, SdoRequest::Unsupported { ccs: 5, .. }));
        for command in [0x00, 0x60, 0xC0, 0xE0] {
            let req = SdoRequest::from_bytes(&[command, 0, 0, 0, 0, 0, 0, 0]).unwrap();
            assert!(
                matches!(req, SdoRequest::Unsupported { .. }),
                "{command:#x}"
            );
        }
    }

    #[test]
    fn bad_input() {
        assert_eq!(
            SdoRequest::from_bytes(&UPLOAD_STATUSWORD[..4]),
            Err(Error::WrongLength {
                expected: 8,
                actual: 4
            })
        );
        assert_eq!(
            SdoRequest::from_bytes(&[0x41, 0, 0, 0, 0, 0, 0, 0]),
            Err(Error::ReservedBits(0x41))
        );
        assert_eq!(
            SdoRequest::from_bytes(&[0x3B, 0x40, 0x60, 0, 0, 0, 0, 0]),
            Err(Error::ReservedBits(0x3B))
        );
        assert_eq!(
            SdoResponse::from_bytes(&[0x61, 0, 0, 0, 0, 0, 0, 0]),
            Err(Error::ReservedBits(0x61))
        );
        let wrong: TestFrame = frame::classic(CobId::new(0x581).unwrap(), &UPLOAD_STATUSWORD);
        assert_eq!(
            SdoRequest::from_frame(&wrong),
            Err(Error::UnexpectedCobId(0x581))
        );
    }

    #[test]
    fn typed_values() {
        assert_eq!(SdoData::i32(-5).to_i32(), Ok(-5));
        assert_eq!(SdoData::f32(0.01).to_f32(), Ok(0.01));
        assert_eq!(SdoData::i8(-1).to_i8(), Ok(-1));
        assert_eq!(SdoData::i16(-300).to_i16(), Ok(-300));
        assert_eq!(SdoData::u8(3).to_u16(), Err(AbortCode::LENGTH_TOO_LOW));
        assert_eq!(SdoData::u32(3).to_u8(), Err(AbortCode::LENGTH_TOO_HIGH));
        assert_eq!(SdoData::from_slice(&[]), None);
        assert_eq!(SdoData::from_slice(&[1, 2, 3, 4, 5]), None);
        assert_eq!(
            SdoData::from_slice(&[1, 2, 3]).map(|d| d.size()),
            Some(Some(3))
        );
        assert_eq!(SdoData::u16(0xBEEF).as_bytes(), &[0xEF, 0xBE]);
    }

    #[test]
    fn client_matches_answers() {
        let up = SdoRequest::Upload { addr: STATUSWORD };
        let down = SdoRequest::Download {
            addr: CONTROLWORD,
            data: SdoData::u16(6),
        };
        let value = SdoResponse::Upload {
            addr: STATUSWORD,
            data: SdoData::u16(0x0250),
        };
        assert_eq!(value.answer_to(&up), Ok(Some(SdoData::u16(0x0250))));
        assert_eq!(value.answer_to(&down), Err(ClientError::Mismatch));
        let ack = SdoResponse::DownloadAck { addr: CONTROLWORD };
        assert_eq!(ack.answer_to(&down), Ok(None));
        let abort = SdoResponse::Abort {
            addr: STATUSWORD,
            code: AbortCode::WRITE_ONLY,
        };
        assert_eq!(
            abort.answer_to(&up),
            Err(ClientError::Aborted(AbortCode::WRITE_ONLY))
        );
        assert_eq!(abort.answer_to(&down), Err(ClientError::Mismatch));
    }

    struct OneObject(u16);

    impl ObjectDictionary for OneObject {
        fn read(&mut self, addr: ObjectAddr) -> Result<SdoData, AbortCode> {
            if addr == CONTROLWORD {
                Ok(SdoData::u16(self.0))
            } else {
                Err(AbortCode::OBJECT_DOES_NOT_EXIST)
            }
        }

        fn write(&mut self, addr: ObjectAddr, data: SdoData) -> Result<(), AbortCode> {
            if addr != CONTROLWORD {
                return Err(AbortCode::OBJECT_DOES_NOT_EXIST);
            }
            self.0 = data.to_u16()?;
            Ok(())
        }
    }

    #[test]
    fn server() {
        let mut od = OneObject(0);
        let write = SdoRequest::Download {
            addr: CONTROLWORD,
            data: SdoData::u16(0x0F),
        };
        assert_eq!(
            serve(&mut od, &write),
            Some(SdoResponse::DownloadAck { addr: CONTROLWORD })
        );
        assert_eq!(od.0, 0x0F);
        let bad_size = SdoRequest::Download {
            addr: CONTROLWORD,
            data: SdoData::u8(1),
        };
        assert_eq!(
            serve(&mut od, &bad_size),
            Some(SdoResponse::Abort {
                addr: CONTROLWORD,
                code: AbortCode::LENGTH_TOO_LOW
            })
        );
        assert_eq!(
            serve(&mut od, &SdoRequest::Upload { addr: STATUSWORD }),
            Some(SdoResponse::Abort {
                addr: STATUSWORD,
                code: AbortCode::OBJECT_DOES_NOT_EXIST
            })
        );
        let client_abort = SdoRequest::Abort {
            addr: CONTROLWORD,
            code: AbortCode::TIMEOUT,
        };
        assert_eq!(serve(&mut od, &client_abort), None);
        let seg = SdoRequest::from_bytes(&SEGMENTED_DOWNLOAD).unwrap();
        assert!(matches!(
            serve(&mut od, &seg),
            Some(SdoResponse::Abort {
                code: AbortCode::UNKNOWN_COMMAND,
                ..
            })
        ));
    }

    #[test]
    fn abort_text() {
        extern crate std;
        use std::string::ToString;
        assert_eq!(
            AbortCode::OBJECT_DOES_NOT_EXIST.to_string(),
            "SDO abort 0x06020000: object does not exist"
        );
        assert_eq!(AbortCode(0x1234_5678).to_string(), "SDO abort 0x12345678");
    }

    #[test]
    fn test_deconstruct_segments() {
        let p = Packet::new_checked(&DOWNLOAD_SEGMENT_LAST[..]).unwrap();
        assert_eq!(p.specifier(), ccs::DOWNLOAD_SEGMENT);
        assert!(p.toggle());
        assert_eq!(p.segment_unused(), 4);
        assert!(p.last());
        assert_eq!(p.segment(), [b'm', b'-', b'c', 0, 0, 0, 0]);
        let p = Packet::new_checked(&SEGMENTED_UPLOAD[..]).unwrap();
        assert_eq!(p.specifier(), scs::INITIATE_UPLOAD);
        assert!(!p.expedited());
        assert!(p.size_indicated());
        assert_eq!(p.addr(), DEVICE_NAME);
        assert_eq!(u32::from_le_bytes(p.data()), 27);
        let p = Packet::new_checked(&UPLOAD_SEGMENT_REQUEST[..]).unwrap();
        assert_eq!(p.specifier(), ccs::UPLOAD_SEGMENT);
        assert!(p.toggle());
    }

    #[test]
    fn test_construct_segments() {
        let mut buf = [0xAA; 8];
        let mut p = Packet::new_unchecked(&mut buf[..]);
        p.set_command(0x19);
        p.set_segment([b'm', b'-', b'c', 0, 0, 0, 0]);
        assert_eq!(buf, DOWNLOAD_SEGMENT_LAST);
        let mut buf = [0xAA; 8];
        let mut p = Packet::new_unchecked(&mut buf[..]);
        p.set_command(0x41);
        p.set_addr(DEVICE_NAME);
        p.set_data(27u32.to_le_bytes());
        assert_eq!(buf, SEGMENTED_UPLOAD);
    }

    #[test]
    fn test_parse_segmented() {
        for (bytes, command) in client_fixtures() {
            assert_eq!(
                ClientCommand::from_bytes(bytes),
                Ok(command),
                "{bytes:02x?}"
            );
        }
        for (bytes, command) in server_fixtures() {
            assert_eq!(
                ServerCommand::from_bytes(bytes),
                Ok(command),
                "{bytes:02x?}"
            );
        }
        // The expedited subsets see the segmented forms as unsupported.
        assert_eq!(
            SdoResponse::from_bytes(&SEGMENTED_UPLOAD),
            Ok(SdoResponse::Unsupported {
                scs: 2,
                addr: DEVICE_NAME
            })
        );
        assert_eq!(
            ClientCommand::from_bytes(&BLOCK_UPLOAD),
            Ok(ClientCommand::Unsupported {
                ccs: 5,
                addr: DEVICE_NAME
            })
        );
        assert_eq!(
            ServerCommand::from_bytes(&[0xC0, 0x08, 0x10, 0, 0, 0, 0, 0]),
            Ok(ServerCommand::Unsupported {
                scs: 6,
                addr: DEVICE_NAME
            })
        );
        // Reserved bits: bits 3..0 of an upload segment request and a download segment
        // response, bit 4 of a segmented initiate.
        assert_eq!(
            ClientCommand::from_bytes(&[0x61, 0, 0, 0, 0, 0, 0, 0]),
            Err(Error::ReservedBits(0x61))
        );
        assert_eq!(
            ServerCommand::from_bytes(&[0x31, 0, 0, 0, 0, 0, 0, 0]),
            Err(Error::ReservedBits(0x31))
        );
        assert_eq!(
            ClientCommand::from_bytes(&[0x31, 0x08, 0x10, 0, 0, 0, 0, 0]),
            Err(Error::ReservedBits(0x31))
        );
        assert_eq!(
            ServerCommand::from_bytes(&[0x51, 0x08, 0x10, 0, 0, 0, 0, 0]),
            Err(Error::ReservedBits(0x51))
        );
    }

    #[test]
    fn test_emit_segmented() {
        for (bytes, command) in client_fixtures() {
            assert_eq!(&command.to_bytes(), bytes, "{command:?}");
            assert_eq!(command.buffer_len(), 8);
        }
        for (bytes, command) in server_fixtures() {
            assert_eq!(&command.to_bytes(), bytes, "{command:?}");
        }
        assert_eq!(
            ClientCommand::from(SdoRequest::Upload { addr: STATUSWORD }).to_bytes(),
            UPLOAD_STATUSWORD
        );
        assert_eq!(
            ServerCommand::from(SdoResponse::Abort {
                addr: STATUSWORD,
                code: AbortCode::READ_ONLY
            })
            .to_bytes(),
            ABORT_READ_ONLY
        );
    }

    #[test]
    fn segment_data() {
        assert_eq!(SegmentData::from_slice(&[0; 8]), None);
        assert!(segment(&[]).is_empty());
        assert_eq!(segment(b"abc").len(), 3);
        assert_eq!(segment(b"abc").as_bytes(), b"abc");
        // An empty last segment: n = 7.
        let empty = ServerCommand::UploadSegment {
            toggle: false,
            data: segment(&[]),
            last: true,
        };
        assert_eq!(empty.to_bytes(), [0x0F, 0, 0, 0, 0, 0, 0, 0]);
        // Bytes past n are not data, whatever they hold.
        assert_eq!(
            ServerCommand::from_bytes(&[0x0B, 1, 2, 3, 4, 5, 6, 7]),
            Ok(ServerCommand::UploadSegment {
                toggle: false,
                data: segment(&[1, 2]),
                last: true
            })
        );
        assert_eq!(
            ClientCommand::from_frame::<TestFrame>(&frame::classic(
                CobId::new(0x603).unwrap(),
                &UPLOAD_SEGMENT_REQUEST
            )),
            Ok((
                NodeId::new(3).unwrap(),
                ClientCommand::UploadSegment { toggle: true }
            ))
        );
        let node = NodeId::new(3).unwrap();
        let reply: TestFrame = ServerCommand::DownloadSegment { toggle: true }.to_frame(node);
        assert_eq!(
            ServerCommand::from_frame(&reply),
            Ok((node, ServerCommand::DownloadSegment { toggle: true }))
        );
    }

    #[test]
    fn every_abort_code_of_cia_301_has_its_description() {
        let table: [(u32, &str); 31] = [
            (0x0503_0000, "toggle bit not alternated"),
            (0x0504_0000, "SDO protocol timed out"),
            (0x0504_0001, "command specifier not valid or unknown"),
            (0x0504_0002, "invalid block size"),
            (0x0504_0003, "invalid sequence number"),
            (0x0504_0004, "CRC error"),
            (0x0504_0005, "out of memory"),
            (0x0601_0000, "unsupported access to an object"),
            (0x0601_0001, "attempt to read a write-only object"),
            (0x0601_0002, "attempt to write a read-only object"),
            (0x0602_0000, "object does not exist"),
            (0x0604_0041, "object cannot be mapped to the PDO"),
            (0x0604_0042, "mapping would exceed the PDO length"),
            (0x0604_0043, "general parameter incompatibility"),
            (0x0604_0047, "general internal incompatibility"),
            (0x0606_0000, "access failed due to a hardware error"),
            (0x0607_0010, "length of service parameter does not match"),
            (0x0607_0012, "length of service parameter too high"),
            (0x0607_0013, "length of service parameter too low"),
            (0x0609_0011, "sub-index does not exist"),
            (0x0609_0030, "invalid value for parameter"),
            (0x0609_0031, "value of parameter written too high"),
            (0x0609_0032, "value of parameter written too low"),
            (0x0609_0036, "maximum value is less than minimum value"),
            (0x060A_0023, "resource not available: SDO connection"),
            (0x0800_0000, "general error"),
            (0x0800_0020, "data cannot be transferred or stored"),
            (
                0x0800_0021,
                "data cannot be stored because of local control",
            ),
            (
                0x0800_0022,
                "data cannot be stored in the present device state",
            ),
            (0x0800_0023, "no object dictionary present"),
            (0x0800_0024, "no data available"),
        ];
        for (code, text) in table {
            assert_eq!(AbortCode(code).description(), Some(text), "{code:#010x}");
        }
        assert_eq!(AbortCode(0x0800_0025).description(), None);
        assert_eq!(AbortCode(0).description(), None);
    }

    fn any_addr() -> impl Strategy<Value = ObjectAddr> {
        (any::<u16>(), any::<u8>()).prop_map(|(index, sub)| ObjectAddr::new(index, sub))
    }

    fn any_sdo_data() -> impl Strategy<Value = SdoData> {
        prop_oneof![
            proptest::collection::vec(any::<u8>(), 1..=4)
                .prop_map(|b| SdoData::from_slice(&b).unwrap()),
            any::<[u8; 4]>().prop_map(SdoData::without_size),
        ]
    }

    fn any_segment() -> impl Strategy<Value = SegmentData> {
        proptest::collection::vec(any::<u8>(), 0..=7).prop_map(|b| segment(&b))
    }

    fn any_client_command() -> impl Strategy<Value = ClientCommand> {
        prop_oneof![
            (any_addr(), any_sdo_data())
                .prop_map(|(addr, data)| ClientCommand::ExpeditedDownload { addr, data }),
            (any_addr(), any::<Option<u32>>())
                .prop_map(|(addr, size)| ClientCommand::InitiateDownload { addr, size }),
            (any::<bool>(), any_segment(), any::<bool>()).prop_map(|(toggle, data, last)| {
                ClientCommand::DownloadSegment { toggle, data, last }
            }),
            any_addr().prop_map(|addr| ClientCommand::InitiateUpload { addr }),
            any::<bool>().prop_map(|toggle| ClientCommand::UploadSegment { toggle }),
            (any_addr(), any::<u32>()).prop_map(|(addr, code)| ClientCommand::Abort {
                addr,
                code: AbortCode(code)
            }),
            (5u8..=7, any_addr()).prop_map(|(ccs, addr)| ClientCommand::Unsupported { ccs, addr }),
        ]
    }

    fn any_server_command() -> impl Strategy<Value = ServerCommand> {
        prop_oneof![
            (any_addr(), any_sdo_data())
                .prop_map(|(addr, data)| ServerCommand::ExpeditedUpload { addr, data }),
            (any_addr(), any::<Option<u32>>())
                .prop_map(|(addr, size)| ServerCommand::InitiateUpload { addr, size }),
            any_addr().prop_map(|addr| ServerCommand::InitiateDownload { addr }),
            any::<bool>().prop_map(|toggle| ServerCommand::DownloadSegment { toggle }),
            (any::<bool>(), any_segment(), any::<bool>()).prop_map(|(toggle, data, last)| {
                ServerCommand::UploadSegment { toggle, data, last }
            }),
            (any_addr(), any::<u32>()).prop_map(|(addr, code)| ServerCommand::Abort {
                addr,
                code: AbortCode(code)
            }),
            (5u8..=7, any_addr()).prop_map(|(scs, addr)| ServerCommand::Unsupported { scs, addr }),
        ]
    }

    proptest! {
        #[test]
        fn client_command_parse_of_emit(command in any_client_command()) {
            prop_assert_eq!(ClientCommand::from_bytes(&command.to_bytes()), Ok(command));
        }

        #[test]
        fn server_command_parse_of_emit(command in any_server_command()) {
            prop_assert_eq!(ServerCommand::from_bytes(&command.to_bytes()), Ok(command));
        }

        #[test]
        fn arbitrary_payloads_never_panic(data in proptest::collection::vec(any::<u8>(), 0..=12)) {
            let client = ClientCommand::from_bytes(&data);
            let server = ServerCommand::from_bytes(&data);
            let _ = SdoRequest::from_bytes(&data);
            let _ = SdoResponse::from_bytes(&data);
            if data.len() != 8 {
                prop_assert!(client.is_err() && server.is_err());
            }
            if let Ok(c) = client {
                prop_assert_eq!(ClientCommand::from_bytes(&c.to_bytes()), Ok(c));
            }
            if let Ok(s) = server {
                prop_assert_eq!(ServerCommand::from_bytes(&s.to_bytes()), Ok(s));
            }
        }

        #[test]
        fn arbitrary_8_byte_payloads_never_panic(data in any::<[u8; 8]>()) {
            if let Ok(c) = ClientCommand::from_bytes(&data) {
                prop_assert_eq!(ClientCommand::from_bytes(&c.to_bytes()), Ok(c));
                if let Ok(request) = SdoRequest::from_bytes(&data) {
                    // The expedited subset agrees with the full set where it says anything.
                    if !matches!(request, SdoRequest::Unsupported { .. }) {
                        prop_assert_eq!(ClientCommand::from(request), c);
                    }
                }
            }
            if let Ok(s) = ServerCommand::from_bytes(&data) {
                prop_assert_eq!(ServerCommand::from_bytes(&s.to_bytes()), Ok(s));
                if let Ok(response) = SdoResponse::from_bytes(&data) {
                    if !matches!(response, SdoResponse::Unsupported { .. }) {
                        prop_assert_eq!(ServerCommand::from(response), s);
                    }
                }
            }
        }
    }

    proptest! {
        #[test]
        fn request_parse_emit_parse(data in any::<[u8; 8]>()) {
            if let Ok(repr) = SdoRequest::from_bytes(&data) {
                prop_assert_eq!(SdoRequest::from_bytes(&repr.to_bytes()), Ok(repr));
            }
        }

        #[test]
        fn response_parse_emit_parse(data in any::<[u8; 8]>()) {
            if let Ok(repr) = SdoResponse::from_bytes(&data) {
                prop_assert_eq!(SdoResponse::from_bytes(&repr.to_bytes()), Ok(repr));
            }
        }

        #[test]
        fn expedited_round_trip(index in any::<u16>(), sub in any::<u8>(),
                                bytes in proptest::collection::vec(any::<u8>(), 1..=4),
                                node in 1u8..=127) {
            let node = NodeId::new(node).unwrap();
            let addr = ObjectAddr::new(index, sub);
            let data = SdoData::from_slice(&bytes).unwrap();
            let req = SdoRequest::Download { addr, data };
            let frame: TestFrame = req.to_frame(node);
            prop_assert_eq!(SdoRequest::from_frame(&frame), Ok((node, req)));
            let resp = SdoResponse::Upload { addr, data };
            let frame: TestFrame = resp.to_frame(node);
            prop_assert_eq!(SdoResponse::from_frame(&frame), Ok((node, resp)));
            prop_assert_eq!(data.as_bytes(), &bytes[..]);
        }
    }
}
