//! The frame every transport carries, its receive timestamp, and the pair of them.

use core::fmt;
use core::time::Duration;
use std::time::{SystemTime, UNIX_EPOCH};

use embedded_can::{ExtendedId, Id, StandardId};
use protocol::bits::{self, FdBits, Stuffing};

/// `can_id` flag of a 29-bit identifier (SocketCAN's `CAN_EFF_FLAG`).
pub const EFF_FLAG: u32 = 0x8000_0000;
/// `can_id` flag of a remote frame (SocketCAN's `CAN_RTR_FLAG`).
pub const RTR_FLAG: u32 = 0x4000_0000;
/// `can_id` flag of an error frame (SocketCAN's `CAN_ERR_FLAG`).
pub const ERR_FLAG: u32 = 0x2000_0000;
/// Valid bits of an 11-bit identifier.
pub const SFF_MASK: u32 = 0x0000_07FF;
/// Valid bits of a 29-bit identifier.
pub const EFF_MASK: u32 = 0x1FFF_FFFF;

/// Largest payload of a classic frame.
pub const CLASSIC_MAX_LEN: usize = 8;
/// Largest payload of a CAN FD frame.
pub const FD_MAX_LEN: usize = 64;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
enum Kind {
    Data,
    Remote,
    Fd { brs: bool, esi: bool },
}

/// A CAN frame: classic data (0..=8 bytes), classic remote, or CAN FD (0..=64 bytes).
///
/// `Copy` and allocation-free. Payload bytes beyond the length are always zero, so equality is
/// equality of what is on the wire. Build classic frames through [`embedded_can::Frame`]
/// (`Frame::new`, `Frame::new_remote`), FD frames with [`Frame::fd`].
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct Frame {
    id: Id,
    kind: Kind,
    /// Payload length; for a remote frame, the requested length (its DLC).
    len: u8,
    data: [u8; FD_MAX_LEN],
}

impl Frame {
    /// A CAN FD frame with bit-rate switching on and the error state indicator off.
    ///
    /// `data` is padded with zero bytes to the next valid FD length (12, 16, 20, 24, 32, 48, 64),
    /// as SocketCAN does. `None` if `data` is longer than 64 bytes.
    pub fn fd(id: impl Into<Id>, data: &[u8]) -> Option<Frame> {
        Frame::fd_with_flags(id, data, true, false)
    }

    /// A CAN FD frame with explicit bit-rate-switch and error-state-indicator flags.
    ///
    /// `None` if `data` is longer than 64 bytes.
    pub fn fd_with_flags(id: impl Into<Id>, data: &[u8], brs: bool, esi: bool) -> Option<Frame> {
        if data.len() > FD_MAX_LEN {
            return None;
        }
        let mut bytes = [0; FD_MAX_LEN];
        bytes[..data.len()].copy_from_slice(data);
        Some(Frame {
            id: id.into(),
            kind: Kind::Fd { brs, esi },
            // At most 64, so the cast is lossless.
            len: bits::fd_padded_len(data.len()) as u8,
            data: bytes,
        })
    }

    /// A classic data frame from a raw identifier: `None` if `raw_id` does not fit 11 bits
    /// (`extended == false`) or 29 bits, or `data` is longer than 8 bytes.
    pub fn from_raw(raw_id: u32, extended: bool, data: &[u8]) -> Option<Frame> {
        <Frame as embedded_can::Frame>::new(raw_to_id(raw_id, extended)?, data)
    }

    /// The identifier.
    pub fn id(&self) -> Id {
        self.id
    }

    /// The identifier as a number, without flags.
    pub fn raw_id(&self) -> u32 {
        match self.id {
            Id::Standard(id) => u32::from(id.as_raw()),
            Id::Extended(id) => id.as_raw(),
        }
    }

    /// The SocketCAN `can_id` word: the identifier with `EFF_FLAG` and `RTR_FLAG` as they apply.
    ///
    /// This is the value kernel receive filters match against.
    pub fn id_word(&self) -> u32 {
        let mut word = self.raw_id();
        if self.is_extended() {
            word |= EFF_FLAG;
        }
        if self.is_remote() {
            word |= RTR_FLAG;
        }
        word
    }

    /// Whether the identifier has 29 bits.
    pub fn is_extended(&self) -> bool {
        matches!(self.id, Id::Extended(_))
    }

    /// Whether this is a classic remote frame.
    pub fn is_remote(&self) -> bool {
        matches!(self.kind, Kind::Remote)
    }

    /// Whether this is a CAN FD frame.
    pub fn is_fd(&self) -> bool {
        matches!(self.kind, Kind::Fd { .. })
    }

    /// Whether this FD frame switches to the data bit rate (false for classic frames).
    pub fn brs(&self) -> bool {
        matches!(self.kind, Kind::Fd { brs: true, .. })
    }

    /// Whether this FD frame's error state indicator is set (false for classic frames).
    pub fn esi(&self) -> bool {
        matches!(self.kind, Kind::Fd { esi: true, .. })
    }

    /// The payload (empty for a remote frame).
    pub fn data(&self) -> &[u8] {
        match self.kind {
            Kind::Remote => &[],
            _ => &self.data[..usize::from(self.len)],
        }
    }

    /// Payload length in bytes; for a remote frame, the length it requests.
    pub fn len(&self) -> usize {
        usize::from(self.len)
    }

    /// Whether the payload is empty (always true for a remote frame).
    pub fn is_empty(&self) -> bool {
        self.data().is_empty()
    }

    /// The 4-bit data length code on the wire.
    pub fn dlc_code(&self) -> u8 {
        match self.kind {
            Kind::Fd { .. } => bits::fd_dlc(self.len()),
            _ => self.len,
        }
    }

    /// Bits on the wire, including the 3-bit intermission, split by bit rate.
    ///
    /// Classic frames have every bit at the nominal rate. See [`protocol::bits`].
    pub fn bits(&self, mode: Stuffing) -> FdBits {
        match self.kind {
            Kind::Data => FdBits {
                nominal: bits::data_frame_bits(self.id, self.data(), mode),
                data: 0,
            },
            Kind::Remote => FdBits {
                nominal: bits::remote_frame_bits(self.id, self.len, mode),
                data: 0,
            },
            Kind::Fd { brs, .. } => bits::fd_frame_bits(self.id, brs, self.data(), mode),
        }
    }

    /// Time the frame occupies a bus, intermission included, with exact bit stuffing.
    ///
    /// `data_bitrate` applies to the data phase of FD frames with bit-rate switching; a rate of 0
    /// counts as no time.
    pub fn transmission_time(&self, bitrate: u32, data_bitrate: u32) -> Duration {
        self.bits(Stuffing::Exact).duration(bitrate, data_bitrate)
    }

    /// The arbitration priority: lower wins.
    ///
    /// The bits of the arbitration field as they appear on the wire, dominant = 0: base
    /// identifier, then RTR/SRR, IDE, identifier extension, RTR. A standard frame beats an
    /// extended frame with the same base identifier, a data frame beats a remote frame with the
    /// same identifier.
    pub fn arbitration_key(&self) -> u32 {
        let rtr = u32::from(self.is_remote());
        match self.id {
            // Bit 31..21 base identifier, 20 RTR, 19 IDE (dominant).
            Id::Standard(id) => (u32::from(id.as_raw()) << 21) | (rtr << 20),
            // Bit 31..21 base identifier, 20 SRR, 19 IDE (both recessive), 18..1 extension, 0 RTR.
            Id::Extended(id) => {
                let raw = id.as_raw();
                ((raw >> 18) << 21) | (1 << 20) | (1 << 19) | ((raw & 0x3_FFFF) << 1) | rtr
            }
        }
    }
}

fn raw_to_id(raw: u32, extended: bool) -> Option<Id> {
    if extended {
        ExtendedId::new(raw).map(Id::Extended)
    } else {
        u16::try_from(raw)
            .ok()
            .and_then(StandardId::new)
            .map(Id::Standard)
    }
}

impl embedded_can::Frame for Frame {
    fn new(id: impl Into<Id>, data: &[u8]) -> Option<Self> {
        if data.len() > CLASSIC_MAX_LEN {
            return None;
        }
        let mut bytes = [0; FD_MAX_LEN];
        bytes[..data.len()].copy_from_slice(data);
        Some(Frame {
            id: id.into(),
            kind: Kind::Data,
            // At most 8.
            len: data.len() as u8,
            data: bytes,
        })
    }

    fn new_remote(id: impl Into<Id>, dlc: usize) -> Option<Self> {
        let len = u8::try_from(dlc).ok().filter(|&dlc| dlc <= 8)?;
        Some(Frame {
            id: id.into(),
            kind: Kind::Remote,
            len,
            data: [0; FD_MAX_LEN],
        })
    }

    fn is_extended(&self) -> bool {
        Frame::is_extended(self)
    }

    fn is_remote_frame(&self) -> bool {
        self.is_remote()
    }

    fn id(&self) -> Id {
        self.id
    }

    fn dlc(&self) -> usize {
        self.len()
    }

    fn data(&self) -> &[u8] {
        Frame::data(self)
    }
}

/// candump's compact form: `123#DEADBEEF`, `12345678#R`, `123##1AABB`.
impl fmt::Display for Frame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.is_extended() {
            write!(f, "{:08X}#", self.raw_id())?;
        } else {
            write!(f, "{:03X}#", self.raw_id())?;
        }
        match self.kind {
            Kind::Remote => {
                f.write_str("R")?;
                if self.len > 0 {
                    write!(f, "{:X}", self.len)?;
                }
                return Ok(());
            }
            Kind::Fd { brs, esi } => {
                write!(f, "#{:X}", u8::from(brs) | (u8::from(esi) << 1))?;
            }
            Kind::Data => {}
        }
        for byte in self.data() {
            write!(f, "{byte:02X}")?;
        }
        Ok(())
    }
}

impl fmt::Debug for Frame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Frame({self})")
    }
}

/// A receive time: the duration since the UNIX epoch (1970-01-01 UTC), to the nanosecond.
///
/// SocketCAN gives the kernel's `SO_TIMESTAMPNS` time; the simulated bus gives its configured
/// epoch plus the virtual time elapsed since the bus was created. Held as nanoseconds (good until
/// the year 2554; later times saturate), so comparing and offsetting stamps is integer arithmetic.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub struct Timestamp(u64);

/// Nanoseconds of a duration, saturating at `u64::MAX`.
pub(crate) fn nanos(duration: Duration) -> u64 {
    u64::try_from(duration.as_nanos()).unwrap_or(u64::MAX)
}

impl Timestamp {
    /// A timestamp `since_epoch` after the UNIX epoch.
    pub fn new(since_epoch: Duration) -> Self {
        Timestamp(nanos(since_epoch))
    }

    /// A timestamp `nanos` nanoseconds after the UNIX epoch.
    pub const fn from_nanos(nanos: u64) -> Self {
        Timestamp(nanos)
    }

    /// The current wall-clock time.
    pub fn now() -> Self {
        Timestamp::from_system_time(SystemTime::now())
    }

    /// A wall-clock time; times before the epoch clamp to the epoch.
    pub fn from_system_time(time: SystemTime) -> Self {
        Timestamp::new(time.duration_since(UNIX_EPOCH).unwrap_or_default())
    }

    /// The duration since the UNIX epoch.
    pub const fn since_epoch(self) -> Duration {
        Duration::from_nanos(self.0)
    }

    /// Nanoseconds since the UNIX epoch.
    pub const fn as_nanos(self) -> u64 {
        self.0
    }

    /// Seconds since the UNIX epoch as a float (loses precision below ~0.1 µs).
    pub fn as_secs_f64(self) -> f64 {
        self.since_epoch().as_secs_f64()
    }

    /// The time from `earlier` to `self`, zero if `earlier` is later.
    pub const fn saturating_since(self, earlier: Timestamp) -> Duration {
        Duration::from_nanos(self.0.saturating_sub(earlier.0))
    }
}

impl core::ops::Add<Duration> for Timestamp {
    type Output = Timestamp;

    /// Saturates at the last representable instant.
    fn add(self, rhs: Duration) -> Timestamp {
        Timestamp(self.0.saturating_add(nanos(rhs)))
    }
}

/// `seconds.microseconds`, as candump prints it.
impl fmt::Display for Timestamp {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}.{:06}",
            self.0 / 1_000_000_000,
            self.0 % 1_000_000_000 / 1_000
        )
    }
}

/// A received frame and the time it arrived.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Received {
    /// The frame.
    pub frame: Frame,
    /// When it was received (end of frame on the simulated bus).
    pub timestamp: Timestamp,
}

#[cfg(test)]
mod test {
    use super::*;
    use embedded_can::Frame as _;

    fn sid(raw: u16) -> StandardId {
        StandardId::new(raw).unwrap()
    }

    #[test]
    fn classic_construction_and_accessors() {
        let frame = Frame::new(sid(0x181), &[1, 2, 3]).unwrap();
        assert_eq!(frame.raw_id(), 0x181);
        assert_eq!(frame.data(), &[1, 2, 3]);
        assert_eq!(frame.dlc(), 3);
        assert!(!frame.is_fd() && !frame.is_remote() && !frame.is_extended());
        assert_eq!(frame.id_word(), 0x181);
        assert!(Frame::new(sid(1), &[0; 9]).is_none());
        assert_eq!(Frame::from_raw(0x800, false, &[]), None);
        assert!(Frame::from_raw(0x800, true, &[]).unwrap().is_extended());
    }

    #[test]
    fn remote_frames_request_a_length_but_carry_nothing() {
        let frame = Frame::new_remote(sid(0x701), 1).unwrap();
        assert!(frame.is_remote());
        assert_eq!(frame.data(), &[] as &[u8]);
        assert_eq!(frame.dlc(), 1);
        assert_eq!(frame.id_word(), 0x701 | RTR_FLAG);
        assert!(Frame::new_remote(sid(1), 9).is_none());
    }

    #[test]
    fn fd_frames_pad_to_valid_lengths() {
        let frame = Frame::fd(sid(0x10), &[0xAA; 9]).unwrap();
        assert_eq!(frame.len(), 12);
        assert_eq!(&frame.data()[9..], &[0, 0, 0]);
        assert_eq!(frame.dlc_code(), 9);
        assert!(frame.brs() && !frame.esi());
        assert!(Frame::fd(sid(0x10), &[0; 65]).is_none());
        let plain = Frame::fd_with_flags(sid(1), &[1], false, true).unwrap();
        assert!(!plain.brs() && plain.esi());
    }

    #[test]
    fn display_is_candump_compact_form() {
        let ext = ExtendedId::new(0x1234_5678).unwrap();
        assert_eq!(
            Frame::new(sid(0x123), &[0xDE, 0xAD, 0xBE, 0xEF])
                .unwrap()
                .to_string(),
            "123#DEADBEEF"
        );
        assert_eq!(Frame::new(ext, &[]).unwrap().to_string(), "12345678#");
        assert_eq!(
            Frame::new_remote(sid(0x80), 0).unwrap().to_string(),
            "080#R"
        );
        assert_eq!(
            Frame::new_remote(ext, 5).unwrap().to_string(),
            "12345678#R5"
        );
        assert_eq!(
            Frame::fd(sid(0x123), &[0x11, 0x22]).unwrap().to_string(),
            "123##11122"
        );
        assert_eq!(
            Frame::fd_with_flags(sid(0x123), &[], false, true)
                .unwrap()
                .to_string(),
            "123##2"
        );
    }

    #[test]
    fn arbitration_follows_the_wire() {
        let std_data = Frame::new(sid(0x100), &[]).unwrap();
        let std_remote = Frame::new_remote(sid(0x100), 0).unwrap();
        let ext_same_base = Frame::new(ExtendedId::new(0x100 << 18).unwrap(), &[]).unwrap();
        let lower = Frame::new(sid(0x0FF), &[]).unwrap();
        assert!(lower.arbitration_key() < std_data.arbitration_key());
        assert!(std_data.arbitration_key() < std_remote.arbitration_key());
        assert!(std_remote.arbitration_key() < ext_same_base.arbitration_key());
        let ext_a = Frame::new(ExtendedId::new(0x0400_0001).unwrap(), &[]).unwrap();
        let ext_b = Frame::new(ExtendedId::new(0x0400_0002).unwrap(), &[]).unwrap();
        assert!(ext_a.arbitration_key() < ext_b.arbitration_key());
    }

    #[test]
    fn transmission_time_at_one_megabit() {
        // 0x000 with no data: 53 bits with exact stuffing (see protocol::bits).
        let frame = Frame::new(sid(0), &[]).unwrap();
        assert_eq!(
            frame.transmission_time(1_000_000, 0),
            Duration::from_micros(53)
        );
    }

    #[test]
    fn timestamp_display_has_microseconds() {
        let ts = Timestamp::new(Duration::new(1_700_000_000, 123_456_789));
        assert_eq!(ts.to_string(), "1700000000.123456");
        assert_eq!(
            (ts + Duration::from_micros(1)).saturating_since(ts),
            Duration::from_micros(1)
        );
    }
}
