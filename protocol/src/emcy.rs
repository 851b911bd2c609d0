//! EMCY (COB-ID 0x080 + node): emergency error code, error register and vendor bytes.
//!
//! Wire format (CiA 301 §7.2.7.3.1): bytes 0..2 error code (u16 LE), byte 2 error register
//! (0x1001), bytes 3..8 manufacturer-specific error field. An error code 0x0000 announces
//! "error reset / no error".

use core::fmt;

use embedded_can::Frame;

use crate::error::{Error, expect_len};
use crate::frame;
use crate::id::{CobId, FunctionCode, NodeId};

mod field {
    use core::ops::Range;
    pub const CODE: Range<usize> = 0..2;
    pub const REGISTER: usize = 2;
    pub const VENDOR: Range<usize> = 3..8;
}

/// Payload length of an EMCY message.
pub const LEN: usize = 8;

/// An emergency error code (CiA 301 table 21, CiA 402 and vendor codes).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(transparent))]
pub struct ErrorCode(pub u16);

impl ErrorCode {
    /// 0x0000: error reset or no error.
    pub const NO_ERROR: ErrorCode = ErrorCode(0x0000);
    /// 0x1000: generic error.
    pub const GENERIC: ErrorCode = ErrorCode(0x1000);
    /// 0x2310: continuous over-current (device output side).
    pub const OVER_CURRENT: ErrorCode = ErrorCode(0x2310);
    /// 0x3210: DC link over-voltage.
    pub const OVER_VOLTAGE: ErrorCode = ErrorCode(0x3210);
    /// 0x7305: incremental sensor 1 fault.
    pub const INCREMENTAL_SENSOR: ErrorCode = ErrorCode(0x7305);
    /// 0x8110: CAN overrun (objects lost).
    pub const CAN_OVERRUN: ErrorCode = ErrorCode(0x8110);
    /// 0x8120: CAN in error passive mode.
    pub const CAN_ERROR_PASSIVE: ErrorCode = ErrorCode(0x8120);
    /// 0x8130: life guard or heartbeat error.
    pub const HEARTBEAT: ErrorCode = ErrorCode(0x8130);
    /// 0x8140: recovered from bus off.
    pub const BUS_OFF_RECOVERED: ErrorCode = ErrorCode(0x8140);
    /// 0x8210: PDO not processed due to length error.
    pub const PDO_LENGTH: ErrorCode = ErrorCode(0x8210);
    /// 0x8220: PDO length exceeded.
    pub const PDO_LENGTH_EXCEEDED: ErrorCode = ErrorCode(0x8220);
    /// 0x8250: RPDO timeout (deadline monitoring, event timer of 0x1400..).
    pub const RPDO_TIMEOUT: ErrorCode = ErrorCode(0x8250);
    /// 0x8611: following error (CiA 402 positioning controller).
    pub const FOLLOWING_ERROR: ErrorCode = ErrorCode(0x8611);
    /// 0xFF00: travel limit reached (manufacturer-specific code of this rig).
    pub const TRAVEL_LIMIT: ErrorCode = ErrorCode(0xFF00);

    /// Return the error register bit a device should set for this code (0x1001).
    pub const fn register_bits(self) -> u8 {
        match self.0 >> 12 {
            0x0 => 0,
            0x2 => register::GENERIC | register::CURRENT,
            0x3 => register::GENERIC | register::VOLTAGE,
            0x4 => register::GENERIC | register::TEMPERATURE,
            0x8 => register::GENERIC | register::COMMUNICATION,
            0xF => register::GENERIC | register::MANUFACTURER,
            _ => register::GENERIC,
        }
    }
}

impl ErrorCode {
    /// Return the CiA 301 error code class (table 21) the code belongs to, by its high bits:
    /// the meaning of a code that has no name of its own.
    pub const fn class(self) -> &'static str {
        match self.0 >> 8 {
            0x00 => "error reset or no error",
            0x10..=0x1F => "generic error",
            0x21 => "current, device input side",
            0x22 => "current inside the device",
            0x23 => "current, device output side",
            0x20..=0x2F => "current",
            0x31 => "mains voltage",
            0x32 => "voltage inside the device",
            0x33 => "output voltage",
            0x30..=0x3F => "voltage",
            0x41 => "ambient temperature",
            0x42 => "device temperature",
            0x40..=0x4F => "temperature",
            0x50..=0x5F => "device hardware",
            0x61 => "internal software",
            0x62 => "user software",
            0x63 => "data set",
            0x60..=0x6F => "device software",
            0x70..=0x7F => "additional modules",
            0x81 => "communication",
            0x82 => "protocol error",
            0x80..=0x8F => "monitoring",
            0x90..=0x9F => "external error",
            0xF0 => "additional functions",
            0xFF => "device specific",
            _ => "reserved",
        }
    }
}

impl fmt::Display for ErrorCode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let name = match *self {
            ErrorCode::NO_ERROR => "no error",
            ErrorCode::GENERIC => "generic error",
            ErrorCode::OVER_CURRENT => "over-current",
            ErrorCode::OVER_VOLTAGE => "over-voltage",
            ErrorCode::INCREMENTAL_SENSOR => "incremental sensor fault",
            ErrorCode::CAN_OVERRUN => "CAN overrun",
            ErrorCode::CAN_ERROR_PASSIVE => "CAN error passive",
            ErrorCode::HEARTBEAT => "heartbeat or life guard error",
            ErrorCode::BUS_OFF_RECOVERED => "recovered from bus off",
            ErrorCode::PDO_LENGTH => "PDO length error",
            ErrorCode::PDO_LENGTH_EXCEEDED => "PDO length exceeded",
            ErrorCode::RPDO_TIMEOUT => "RPDO timeout",
            ErrorCode::FOLLOWING_ERROR => "following error",
            ErrorCode::TRAVEL_LIMIT => "travel limit",
            _ => return write!(f, "error {:#06x}", self.0),
        };
        write!(f, "{name} ({:#06x})", self.0)
    }
}

/// Bits of the error register (0x1001).
pub mod register {
    /// Bit 0: generic error (set whenever any error is present).
    pub const GENERIC: u8 = 0x01;
    /// Bit 1: current.
    pub const CURRENT: u8 = 0x02;
    /// Bit 2: voltage.
    pub const VOLTAGE: u8 = 0x04;
    /// Bit 3: temperature.
    pub const TEMPERATURE: u8 = 0x08;
    /// Bit 4: communication error (overrun, error state).
    pub const COMMUNICATION: u8 = 0x10;
    /// Bit 5: device profile specific.
    pub const DEVICE_PROFILE: u8 = 0x20;
    /// Bit 7: manufacturer-specific.
    pub const MANUFACTURER: u8 = 0x80;
}

/// A read/write view of an EMCY payload.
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

    /// Return the error code.
    pub fn code(&self) -> ErrorCode {
        let b = &self.buffer.as_ref()[field::CODE];
        ErrorCode(u16::from_le_bytes([b[0], b[1]]))
    }

    /// Return the error register.
    pub fn register(&self) -> u8 {
        self.buffer.as_ref()[field::REGISTER]
    }

    /// Return the manufacturer-specific error field.
    pub fn vendor(&self) -> [u8; 5] {
        let mut out = [0; 5];
        out.copy_from_slice(&self.buffer.as_ref()[field::VENDOR]);
        out
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> Packet<T> {
    /// Set the error code.
    pub fn set_code(&mut self, code: ErrorCode) {
        self.buffer.as_mut()[field::CODE].copy_from_slice(&code.0.to_le_bytes());
    }

    /// Set the error register.
    pub fn set_register(&mut self, register: u8) {
        self.buffer.as_mut()[field::REGISTER] = register;
    }

    /// Set the manufacturer-specific error field.
    pub fn set_vendor(&mut self, vendor: [u8; 5]) {
        self.buffer.as_mut()[field::VENDOR].copy_from_slice(&vendor);
    }
}

/// A validated EMCY message.
///
/// The reserved bit 6 of the error register is passed through rather than rejected: dropping
/// an emergency over a reserved bit would hide a fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct EmcyRepr {
    /// The error code.
    pub code: ErrorCode,
    /// The error register (0x1001) at the time of the error.
    pub register: u8,
    /// The manufacturer-specific error field.
    pub vendor: [u8; 5],
}

impl EmcyRepr {
    /// An EMCY for `code` with the register bits [`ErrorCode::register_bits`] and no vendor data.
    pub const fn new(code: ErrorCode) -> EmcyRepr {
        EmcyRepr {
            code,
            register: code.register_bits(),
            vendor: [0; 5],
        }
    }

    /// Parse a checked packet (every 8-byte payload is a valid EMCY).
    ///
    /// # Errors
    /// None at present; the `Result` keeps the signature of the other families.
    pub fn parse<T: AsRef<[u8]> + ?Sized>(packet: &Packet<&T>) -> Result<EmcyRepr, Error> {
        Ok(EmcyRepr {
            code: packet.code(),
            register: packet.register(),
            vendor: packet.vendor(),
        })
    }

    /// Return the payload length.
    pub const fn buffer_len(&self) -> usize {
        LEN
    }

    /// Write the message into a packet of [`LEN`] bytes.
    pub fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(&self, packet: &mut Packet<T>) {
        packet.set_code(self.code);
        packet.set_register(self.register);
        packet.set_vendor(self.vendor);
    }

    /// Return the payload.
    pub fn to_bytes(&self) -> [u8; LEN] {
        let mut buf = [0; LEN];
        self.emit(&mut Packet::new_unchecked(&mut buf[..]));
        buf
    }

    /// Decode an EMCY frame (COB-ID 0x081..=0x0FF) into the producer and the message.
    ///
    /// # Errors
    /// [`Error::UnexpectedCobId`] for another COB-ID, [`Error::WrongLength`].
    pub fn from_frame<F: Frame>(frame: &F) -> Result<(NodeId, EmcyRepr), Error> {
        let (cob, data) = frame::cob_and_data(frame)?;
        match cob.function() {
            (FunctionCode::Emcy, Some(node)) => {
                Ok((node, EmcyRepr::parse(&Packet::new_checked(data)?)?))
            }
            _ => Err(Error::UnexpectedCobId(cob.raw())),
        }
    }

    /// Build the EMCY frame of `node`.
    pub fn to_frame<F: Frame>(&self, node: NodeId) -> F {
        frame::classic(CobId::emcy(node), &self.to_bytes())
    }
}

#[cfg(test)]
mod test {
    use super::*;
    use crate::frame::TestFrame;
    use proptest::prelude::*;

    /// RPDO timeout, register = generic | communication, vendor bytes 1..5.
    static RPDO_TIMEOUT: [u8; 8] = [0x50, 0x82, 0x11, 0x01, 0x02, 0x03, 0x04, 0x05];

    fn repr() -> EmcyRepr {
        EmcyRepr {
            code: ErrorCode::RPDO_TIMEOUT,
            register: 0x11,
            vendor: [1, 2, 3, 4, 5],
        }
    }

    #[test]
    fn test_deconstruct() {
        let p = Packet::new_checked(&RPDO_TIMEOUT[..]).unwrap();
        assert_eq!(p.code(), ErrorCode(0x8250));
        assert_eq!(p.register(), 0x11);
        assert_eq!(p.vendor(), [1, 2, 3, 4, 5]);
    }

    #[test]
    fn test_construct() {
        let mut buf = [0xEE; 8];
        let mut p = Packet::new_unchecked(&mut buf[..]);
        p.set_code(ErrorCode::RPDO_TIMEOUT);
        p.set_register(0x11);
        p.set_vendor([1, 2, 3, 4, 5]);
        assert_eq!(buf, RPDO_TIMEOUT);
    }

    #[test]
    fn test_parse() {
        let p = Packet::new_checked(&RPDO_TIMEOUT[..]).unwrap();
        assert_eq!(EmcyRepr::parse(&p), Ok(repr()));
    }

    #[test]
    fn test_emit() {
        assert_eq!(repr().to_bytes(), RPDO_TIMEOUT);
        let node = NodeId::new(1).unwrap();
        let frame: TestFrame = repr().to_frame(node);
        assert_eq!(frame::frame_cob_id(&frame).map(CobId::raw), Ok(0x081));
        assert_eq!(EmcyRepr::from_frame(&frame), Ok((node, repr())));
    }

    #[test]
    fn codes_and_register() {
        assert_eq!(ErrorCode::HEARTBEAT.0, 0x8130);
        assert_eq!(ErrorCode::FOLLOWING_ERROR.0, 0x8611);
        assert_eq!(ErrorCode::INCREMENTAL_SENSOR.0, 0x7305);
        assert_eq!(ErrorCode::TRAVEL_LIMIT.0, 0xFF00);
        assert_eq!(ErrorCode::GENERIC.0, 0x1000);
        assert_eq!(EmcyRepr::new(ErrorCode::HEARTBEAT).register, 0x11);
        assert_eq!(EmcyRepr::new(ErrorCode::TRAVEL_LIMIT).register, 0x81);
        assert_eq!(EmcyRepr::new(ErrorCode::NO_ERROR).register, 0x00);
        extern crate std;
        use std::string::ToString;
        assert_eq!(ErrorCode::RPDO_TIMEOUT.to_string(), "RPDO timeout (0x8250)");
        assert_eq!(ErrorCode(0x1234).to_string(), "error 0x1234");
    }

    #[test]
    fn bad_input() {
        let node = NodeId::new(2).unwrap();
        let short: TestFrame = frame::classic(CobId::emcy(node), &RPDO_TIMEOUT[..7]);
        assert_eq!(
            EmcyRepr::from_frame(&short),
            Err(Error::WrongLength {
                expected: 8,
                actual: 7
            })
        );
        let sync: TestFrame = frame::classic(CobId::SYNC, &RPDO_TIMEOUT);
        assert_eq!(
            EmcyRepr::from_frame(&sync),
            Err(Error::UnexpectedCobId(0x080))
        );
    }

    proptest! {
        #[test]
        fn round_trip(data in any::<[u8; 8]>(), node in 1u8..=127) {
            let node = NodeId::new(node).unwrap();
            let repr = EmcyRepr::parse(&Packet::new_checked(&data[..]).unwrap()).unwrap();
            prop_assert_eq!(repr.to_bytes(), data);
            let frame: TestFrame = repr.to_frame(node);
            prop_assert_eq!(EmcyRepr::from_frame(&frame), Ok((node, repr)));
        }
    }

    #[test]
    fn code_classes() {
        assert_eq!(ErrorCode(0x2311).class(), "current, device output side");
        assert_eq!(ErrorCode::CAN_OVERRUN.class(), "communication");
        assert_eq!(ErrorCode(0x8611).class(), "monitoring");
        assert_eq!(ErrorCode(0xFF42).class(), "device specific");
        assert_eq!(ErrorCode(0x0000).class(), "error reset or no error");
        assert_eq!(ErrorCode(0xA000).class(), "reserved");
    }
}
