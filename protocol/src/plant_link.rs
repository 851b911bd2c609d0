//! The plant link (emulation only, CAN FD on its own bus): the ground-truth state of the
//! simulated plant, published by the drive emulator after every physics step (or every N-th,
//! `drive.plant_state_every`).
//!
//! Wire format, one CAN FD frame of 64 bytes on [`PLANT_STATE_ID`] (rig block 0), little-endian.
//! When one plant link carries several rigs (emulator processes that serve several rigs'
//! nodes), rig block `k` publishes on [`plant_state_id`]`(k)` = 0x010 + `k`, so the IDs
//! 0x010..=0x02E carry blocks 0..=30 and a consumer tells the rigs apart by the ID alone:
//!
//! | bytes | field | unit |
//! |---|---|---|
//! | 0..8 | `time_s`, f64 | s of simulation time |
//! | 8..16 | `position[0]`, f64 | cart x (m) or arm θ (rad) |
//! | 16..24 | `position[1]`, f64 | pendulum φ / α (rad) |
//! | 24..32 | `velocity[0]`, f64 | m/s or rad/s |
//! | 32..40 | `velocity[1]`, f64 | rad/s |
//! | 40..44 | `command`, f32 | the command applied to the plant (V-equivalent) |
//! | 44 | `flags` | [`flags`] bits |
//! | 45 | format version, [`VERSION`] | |
//! | 46..48 | reserved, 0 | |
//! | 48..56 | `stamp_ns`, u64 | ns: the instant the state was true on the publisher's clock |
//! | 56..60 | `acceleration[0]`, f32 | m/s² or rad/s² |
//! | 60..64 | `acceleration[1]`, f32 | rad/s² |
//!
//! `time_s` counts from the publisher's own start; `stamp_ns` places the state on the clock
//! the nodes share (the kernel's realtime clock on SocketCAN, ns since the UNIX epoch; the
//! virtual time on the simulated bus), so that a consumer in another process knows when the
//! state was true however late its frame arrived. 0 means the publisher did not say.
//!
//! The accelerations are the rates of the velocities at the stamp with the command held, so
//! that a consumer sampling between two states extrapolates to second order: a velocity servo
//! follows a new command within its lag, and a first-order guess from a state a publishing
//! interval old reads the cart ahead or behind by tens of micrometres, enough to feed back.

use embedded_can::Frame;

use crate::error::{Error, expect_len};
use crate::frame;
use crate::id::CobId;

/// The CAN ID of the plant state frame.
pub const PLANT_STATE_ID: CobId = match CobId::new(0x010) {
    Some(id) => id,
    None => CobId::NMT,
};

/// The most rig blocks one plant link carries ([`plant_state_id`]).
pub const MAX_RIG_BLOCKS: u8 = 31;

/// Return the CAN ID of rig block `block`'s plant state frames, or `None` for a block at or
/// above [`MAX_RIG_BLOCKS`].
pub const fn plant_state_id(block: u8) -> Option<CobId> {
    if block >= MAX_RIG_BLOCKS {
        return None;
    }
    CobId::new(PLANT_STATE_ID.raw() + block as u16)
}

/// Return the rig block whose plant state frames use `cob`, if any.
pub const fn rig_block_of(cob: CobId) -> Option<u8> {
    let raw = cob.raw();
    let base = PLANT_STATE_ID.raw();
    if raw >= base && raw < base + MAX_RIG_BLOCKS as u16 {
        Some((raw - base) as u8)
    } else {
        None
    }
}

/// The payload length: 64 bytes, a valid CAN FD length.
pub const LEN: usize = 64;

/// The format version this crate writes and reads.
pub const VERSION: u8 = 3;

mod field {
    use core::ops::Range;
    pub const TIME: Range<usize> = 0..8;
    pub const POSITION_0: Range<usize> = 8..16;
    pub const POSITION_1: Range<usize> = 16..24;
    pub const VELOCITY_0: Range<usize> = 24..32;
    pub const VELOCITY_1: Range<usize> = 32..40;
    pub const COMMAND: Range<usize> = 40..44;
    pub const FLAGS: usize = 44;
    pub const VERSION: usize = 45;
    pub const RESERVED: Range<usize> = 46..48;
    pub const STAMP: Range<usize> = 48..56;
    pub const ACCELERATION_0: Range<usize> = 56..60;
    pub const ACCELERATION_1: Range<usize> = 60..64;
}

/// Bits of [`PlantState::flags`].
pub mod flags {
    /// The drive is in a fault state.
    pub const FAULT: u8 = 1 << 0;
    /// The cart is at a rail travel limit.
    pub const TRAVEL_LIMIT: u8 = 1 << 1;
    /// The plant is the rotary (Furuta) pendulum rather than the cart.
    pub const ROTARY: u8 = 1 << 2;
    /// The command is saturated.
    pub const SATURATED: u8 = 1 << 3;
}

/// A read/write view of a plant state payload.
///
/// After [`Packet::new_checked`] succeeds no accessor panics.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Packet<T: AsRef<[u8]>> {
    buffer: T,
}

fn f64_at(b: &[u8], r: core::ops::Range<usize>) -> f64 {
    let mut raw = [0; 8];
    raw.copy_from_slice(&b[r]);
    f64::from_le_bytes(raw)
}

fn f32_at(b: &[u8], r: core::ops::Range<usize>) -> f32 {
    let mut raw = [0; 4];
    raw.copy_from_slice(&b[r]);
    f32::from_le_bytes(raw)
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

    /// Return the simulation time (s).
    pub fn time_s(&self) -> f64 {
        f64_at(self.buffer.as_ref(), field::TIME)
    }

    /// Return the two positions.
    pub fn position(&self) -> [f64; 2] {
        let b = self.buffer.as_ref();
        [f64_at(b, field::POSITION_0), f64_at(b, field::POSITION_1)]
    }

    /// Return the two velocities.
    pub fn velocity(&self) -> [f64; 2] {
        let b = self.buffer.as_ref();
        [f64_at(b, field::VELOCITY_0), f64_at(b, field::VELOCITY_1)]
    }

    /// Return the applied command.
    pub fn command(&self) -> f32 {
        f32_at(self.buffer.as_ref(), field::COMMAND)
    }

    /// Return the two accelerations.
    pub fn acceleration(&self) -> [f32; 2] {
        let b = self.buffer.as_ref();
        [
            f32_at(b, field::ACCELERATION_0),
            f32_at(b, field::ACCELERATION_1),
        ]
    }

    /// Return the flags.
    pub fn flags(&self) -> u8 {
        self.buffer.as_ref()[field::FLAGS]
    }

    /// Return the format version byte.
    pub fn version(&self) -> u8 {
        self.buffer.as_ref()[field::VERSION]
    }

    /// Return the instant the state was true (ns on the publisher's clock; 0: not said).
    pub fn stamp_ns(&self) -> u64 {
        let mut raw = [0; 8];
        raw.copy_from_slice(&self.buffer.as_ref()[field::STAMP]);
        u64::from_le_bytes(raw)
    }

    /// Return the first non-zero reserved byte, if any.
    pub fn reserved_nonzero(&self) -> Option<u8> {
        let b = self.buffer.as_ref();
        b[field::RESERVED].iter().copied().find(|&x| x != 0)
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> Packet<T> {
    /// Set the simulation time.
    pub fn set_time_s(&mut self, t: f64) {
        self.buffer.as_mut()[field::TIME].copy_from_slice(&t.to_le_bytes());
    }

    /// Set the positions.
    pub fn set_position(&mut self, p: [f64; 2]) {
        let b = self.buffer.as_mut();
        b[field::POSITION_0].copy_from_slice(&p[0].to_le_bytes());
        b[field::POSITION_1].copy_from_slice(&p[1].to_le_bytes());
    }

    /// Set the velocities.
    pub fn set_velocity(&mut self, v: [f64; 2]) {
        let b = self.buffer.as_mut();
        b[field::VELOCITY_0].copy_from_slice(&v[0].to_le_bytes());
        b[field::VELOCITY_1].copy_from_slice(&v[1].to_le_bytes());
    }

    /// Set the applied command.
    pub fn set_command(&mut self, u: f32) {
        self.buffer.as_mut()[field::COMMAND].copy_from_slice(&u.to_le_bytes());
    }

    /// Set the accelerations.
    pub fn set_acceleration(&mut self, a: [f32; 2]) {
        let b = self.buffer.as_mut();
        b[field::ACCELERATION_0].copy_from_slice(&a[0].to_le_bytes());
        b[field::ACCELERATION_1].copy_from_slice(&a[1].to_le_bytes());
    }

    /// Set the flags.
    pub fn set_flags(&mut self, flags: u8) {
        self.buffer.as_mut()[field::FLAGS] = flags;
    }

    /// Set the instant the state was true.
    pub fn set_stamp_ns(&mut self, stamp_ns: u64) {
        self.buffer.as_mut()[field::STAMP].copy_from_slice(&stamp_ns.to_le_bytes());
    }

    /// Set the version byte and clear the reserved bytes.
    pub fn set_version(&mut self, version: u8) {
        let b = self.buffer.as_mut();
        b[field::VERSION] = version;
        b[field::RESERVED].fill(0);
    }
}

/// The true plant state at one physics step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlantState {
    /// Simulation time (s).
    pub time_s: f64,
    /// `position[0]`: cart x (m) or arm θ (rad); `position[1]`: pendulum φ / α (rad), 0 = upright.
    pub position: [f64; 2],
    /// The time derivatives of `position`.
    pub velocity: [f64; 2],
    /// The rates of `velocity` with `command` held.
    pub acceleration: [f32; 2],
    /// The command applied to the plant at this step (V-equivalent, after saturation).
    pub command: f32,
    /// [`flags`] bits.
    pub flags: u8,
    /// The instant the state was true on the clock the nodes share, in ns (see the module
    /// note); 0 when not known.
    pub stamp_ns: u64,
}

impl PlantState {
    /// Parse a checked packet.
    ///
    /// # Errors
    /// [`Error::UnknownVersion`], [`Error::ReservedBits`] for non-zero reserved bytes,
    /// [`Error::NonFinite`] for a NaN or infinite field.
    pub fn parse<T: AsRef<[u8]> + ?Sized>(packet: &Packet<&T>) -> Result<PlantState, Error> {
        if packet.version() != VERSION {
            return Err(Error::UnknownVersion(packet.version()));
        }
        if let Some(bad) = packet.reserved_nonzero() {
            return Err(Error::ReservedBits(bad));
        }
        let state = PlantState {
            time_s: packet.time_s(),
            position: packet.position(),
            velocity: packet.velocity(),
            acceleration: packet.acceleration(),
            command: packet.command(),
            flags: packet.flags(),
            stamp_ns: packet.stamp_ns(),
        };
        let finite = state.time_s.is_finite()
            && state.position.iter().all(|x| x.is_finite())
            && state.velocity.iter().all(|x| x.is_finite())
            && state.acceleration.iter().all(|a| a.is_finite())
            && state.command.is_finite();
        if finite {
            Ok(state)
        } else {
            Err(Error::NonFinite)
        }
    }

    /// Return the payload length.
    pub const fn buffer_len(&self) -> usize {
        LEN
    }

    /// Write the state into a packet of [`LEN`] bytes.
    pub fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(&self, packet: &mut Packet<T>) {
        packet.set_time_s(self.time_s);
        packet.set_position(self.position);
        packet.set_velocity(self.velocity);
        packet.set_acceleration(self.acceleration);
        packet.set_command(self.command);
        packet.set_flags(self.flags);
        packet.set_version(VERSION);
        packet.set_stamp_ns(self.stamp_ns);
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
    /// As [`Packet::new_checked`] and [`PlantState::parse`].
    pub fn from_bytes(data: &[u8]) -> Result<PlantState, Error> {
        PlantState::parse(&Packet::new_checked(data)?)
    }

    /// Decode a plant state frame.
    ///
    /// # Errors
    /// [`Error::UnexpectedCobId`] for another ID, and the errors of [`PlantState::from_bytes`].
    pub fn from_frame<F: Frame>(frame: &F) -> Result<PlantState, Error> {
        let (cob, data) = frame::cob_and_data(frame)?;
        if cob != PLANT_STATE_ID {
            return Err(Error::UnexpectedCobId(cob.raw()));
        }
        PlantState::from_bytes(data)
    }

    /// Build the CAN FD frame, or `None` if `F` cannot carry 64 bytes (a classic-only frame).
    pub fn to_frame<F: Frame>(&self) -> Option<F> {
        frame::fd(PLANT_STATE_ID, &self.to_bytes())
    }
}

#[cfg(test)]
mod test {
    use super::*;
    use crate::frame::TestFrame;
    use proptest::prelude::*;

    /// t = 1.5 s, x = 0.25 m, φ = −0.125 rad, ẋ = 2 m/s, φ̇ = −0.5 rad/s, u = 1.5 V,
    /// flags = rotary | saturated, stamped 1.5 s + 1 ns after the clock's epoch,
    /// accelerating at 3 m/s² and −0.25 rad/s².
    static STATE: [u8; 64] = [
        0, 0, 0, 0, 0, 0, 0xF8, 0x3F, // 1.5
        0, 0, 0, 0, 0, 0, 0xD0, 0x3F, // 0.25
        0, 0, 0, 0, 0, 0, 0xC0, 0xBF, // -0.125
        0, 0, 0, 0, 0, 0, 0x00, 0x40, // 2.0
        0, 0, 0, 0, 0, 0, 0xE0, 0xBF, // -0.5
        0, 0, 0xC0, 0x3F, // 1.5f32
        0x0C, 0x03, 0, 0, //
        0x01, 0x2F, 0x68, 0x59, 0, 0, 0, 0, // 1_500_000_001 ns
        0, 0, 0x40, 0x40, // 3.0f32
        0, 0, 0x80, 0xBE, // -0.25f32
    ];

    fn repr() -> PlantState {
        PlantState {
            time_s: 1.5,
            position: [0.25, -0.125],
            velocity: [2.0, -0.5],
            acceleration: [3.0, -0.25],
            command: 1.5,
            flags: flags::ROTARY | flags::SATURATED,
            stamp_ns: 1_500_000_001,
        }
    }

    #[test]
    fn test_deconstruct() {
        let p = Packet::new_checked(&STATE[..]).unwrap();
        assert_eq!(p.time_s(), 1.5);
        assert_eq!(p.position(), [0.25, -0.125]);
        assert_eq!(p.velocity(), [2.0, -0.5]);
        assert_eq!(p.command(), 1.5);
        assert_eq!(p.acceleration(), [3.0, -0.25]);
        assert_eq!(p.flags(), 0x0C);
        assert_eq!(p.version(), VERSION);
        assert_eq!(p.stamp_ns(), 1_500_000_001);
    }

    #[test]
    fn test_construct() {
        let mut buf = [0xFF; 64];
        let mut p = Packet::new_unchecked(&mut buf[..]);
        p.set_time_s(1.5);
        p.set_position([0.25, -0.125]);
        p.set_velocity([2.0, -0.5]);
        p.set_command(1.5);
        p.set_acceleration([3.0, -0.25]);
        p.set_flags(0x0C);
        p.set_version(VERSION);
        p.set_stamp_ns(1_500_000_001);
        assert_eq!(buf, STATE);
    }

    #[test]
    fn test_parse() {
        assert_eq!(PlantState::from_bytes(&STATE), Ok(repr()));
    }

    #[test]
    fn test_emit() {
        assert_eq!(repr().to_bytes(), STATE);
        let frame: TestFrame = repr().to_frame().unwrap();
        assert_eq!(frame::frame_cob_id(&frame), Ok(PLANT_STATE_ID));
        assert_eq!(PlantState::from_frame(&frame), Ok(repr()));
    }

    #[test]
    fn each_rig_block_has_its_own_plant_state_id() {
        let ids: Vec<u16> = (0..MAX_RIG_BLOCKS)
            .map(|b| plant_state_id(b).unwrap().raw())
            .collect();
        assert_eq!((ids[0], ids[1], ids[30]), (0x010, 0x011, 0x02E));
        assert_eq!(plant_state_id(MAX_RIG_BLOCKS), None);
        for b in 0..MAX_RIG_BLOCKS {
            assert_eq!(rig_block_of(plant_state_id(b).unwrap()), Some(b));
        }
        assert_eq!(rig_block_of(CobId::new(0x00F).unwrap()), None);
        assert_eq!(rig_block_of(CobId::new(0x02F).unwrap()), None);
    }

    #[test]
    fn bad_input() {
        assert_eq!(
            PlantState::from_bytes(&STATE[..8]),
            Err(Error::WrongLength {
                expected: 64,
                actual: 8
            })
        );
        let mut bad = STATE;
        bad[45] = 1;
        assert_eq!(PlantState::from_bytes(&bad), Err(Error::UnknownVersion(1)));
        for (at, value) in [(46, 7), (47, 1)] {
            let mut bad = STATE;
            bad[at] = value;
            assert_eq!(
                PlantState::from_bytes(&bad),
                Err(Error::ReservedBits(value))
            );
        }
        let mut nan = repr();
        nan.velocity[1] = f64::NAN;
        assert_eq!(
            PlantState::from_bytes(&nan.to_bytes()),
            Err(Error::NonFinite)
        );
        let mut nan = repr();
        nan.acceleration[0] = f32::NAN;
        assert_eq!(
            PlantState::from_bytes(&nan.to_bytes()),
            Err(Error::NonFinite)
        );
        let mut inf = repr();
        inf.command = f32::INFINITY;
        assert_eq!(
            PlantState::from_bytes(&inf.to_bytes()),
            Err(Error::NonFinite)
        );
    }

    proptest! {
        #[test]
        fn round_trip(t in -1e9f64..1e9, p0 in any::<f64>(), p1 in -10f64..10.0,
                      v0 in -1e3f64..1e3, v1 in -1e3f64..1e3, u in -100f32..100.0, f in any::<u8>(),
                      stamp_ns in any::<u64>(), a0 in -1e4f32..1e4, a1 in -1e4f32..1e4) {
            let state = PlantState { time_s: t, position: [p0, p1], velocity: [v0, v1], acceleration: [a0, a1], command: u, flags: f, stamp_ns };
            match PlantState::from_bytes(&state.to_bytes()) {
                Ok(back) => prop_assert_eq!(back, state),
                Err(e) => {
                    prop_assert_eq!(e, Error::NonFinite);
                    prop_assert!(!p0.is_finite());
                }
            }
        }

        #[test]
        fn total(data in proptest::collection::vec(any::<u8>(), 0..=64)) {
            if let Ok(state) = PlantState::from_bytes(&data) {
                prop_assert_eq!(&state.to_bytes()[..], &data[..]);
            }
        }
    }
}
