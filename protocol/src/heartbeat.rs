//! NMT error control (COB-ID 0x700 + node): heartbeat and boot-up, and the NMT slave state
//! machine as pure code.
//!
//! Wire format (CiA 301 §7.2.8.3.2): one byte, the NMT state in bits 6..0; bit 7 is the
//! node-guarding toggle bit, which a heartbeat leaves 0. A boot-up message is a heartbeat with
//! state 0x00.

use embedded_can::Frame;

use crate::error::{Error, expect_len};
use crate::frame;
use crate::id::{CobId, FunctionCode, NodeId};
use crate::nmt::NmtCommand;

mod field {
    pub const STATE: usize = 0;
}

/// Payload length of a heartbeat.
pub const LEN: usize = 1;

/// Return the first instant after `after` on the grid `phase + j·period` (j ≥ 0; the phase
/// taken modulo the period); `after + period` for a zero period.
pub fn next_on_grid(
    after: core::time::Duration,
    period: core::time::Duration,
    phase: core::time::Duration,
) -> core::time::Duration {
    let period_ns = period.as_nanos();
    if period_ns == 0 {
        return after + period;
    }
    let phase_ns = phase.as_nanos() % period_ns;
    let after_ns = after.as_nanos();
    let next_ns = if after_ns < phase_ns {
        phase_ns
    } else {
        phase_ns + ((after_ns - phase_ns) / period_ns + 1) * period_ns
    };
    let secs = u64::try_from(next_ns / 1_000_000_000).unwrap_or(u64::MAX);
    core::time::Duration::new(secs, (next_ns % 1_000_000_000) as u32)
}

/// The NMT state byte of a heartbeat.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum NmtState {
    /// 0x00: boot-up message (the node has just initialised).
    BootUp,
    /// 0x04: Stopped.
    Stopped,
    /// 0x05: Operational.
    Operational,
    /// 0x7F: Pre-operational.
    PreOperational,
    /// Any other 7-bit state value.
    Unknown(u8),
}

impl From<u8> for NmtState {
    fn from(raw: u8) -> Self {
        match raw {
            0x00 => NmtState::BootUp,
            0x04 => NmtState::Stopped,
            0x05 => NmtState::Operational,
            0x7F => NmtState::PreOperational,
            other => NmtState::Unknown(other),
        }
    }
}

impl From<NmtState> for u8 {
    fn from(state: NmtState) -> u8 {
        match state {
            NmtState::BootUp => 0x00,
            NmtState::Stopped => 0x04,
            NmtState::Operational => 0x05,
            NmtState::PreOperational => 0x7F,
            NmtState::Unknown(raw) => raw,
        }
    }
}

/// What a reset command asks the node to reset before it boots again.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Reset {
    /// Reset node: application and communication parameters to their power-on values.
    Application,
    /// Reset communication: communication parameters (0x1000..0x1FFF) only.
    Communication,
}

/// The result of an NMT command on a slave.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct NmtTransition {
    /// The state after the command.
    pub state: NmtState,
    /// `Some` if the node must reset, send its boot-up message and then call
    /// [`NmtState::after_boot`].
    pub reset: Option<Reset>,
}

impl NmtState {
    /// Apply an NMT command received by a slave in this state (CiA 301 figure 48).
    ///
    /// `BootUp` stands for the Initialising state: it accepts only the reset commands. Unknown
    /// commands leave the state unchanged.
    pub const fn on_command(self, command: NmtCommand) -> NmtTransition {
        let same = NmtTransition {
            state: self,
            reset: None,
        };
        match command {
            NmtCommand::ResetNode => NmtTransition {
                state: NmtState::BootUp,
                reset: Some(Reset::Application),
            },
            NmtCommand::ResetCommunication => NmtTransition {
                state: NmtState::BootUp,
                reset: Some(Reset::Communication),
            },
            _ if matches!(self, NmtState::BootUp | NmtState::Unknown(_)) => same,
            NmtCommand::Start => NmtTransition {
                state: NmtState::Operational,
                reset: None,
            },
            NmtCommand::Stop => NmtTransition {
                state: NmtState::Stopped,
                reset: None,
            },
            NmtCommand::EnterPreOperational => NmtTransition {
                state: NmtState::PreOperational,
                reset: None,
            },
            NmtCommand::Unknown(_) => same,
        }
    }

    /// Leave Initialising after the boot-up message was sent: the node is Pre-operational.
    pub const fn after_boot(self) -> NmtState {
        match self {
            NmtState::BootUp => NmtState::PreOperational,
            other => other,
        }
    }

    /// True if the node may send and receive PDOs in this state.
    pub const fn pdo_allowed(self) -> bool {
        matches!(self, NmtState::Operational)
    }

    /// True if the node answers SDO requests in this state.
    pub const fn sdo_allowed(self) -> bool {
        matches!(self, NmtState::Operational | NmtState::PreOperational)
    }
}

/// A read/write view of a heartbeat payload.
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

    /// Return the raw state byte, toggle bit included.
    pub fn raw(&self) -> u8 {
        self.buffer.as_ref()[field::STATE]
    }

    /// Return the node-guarding toggle bit (bit 7).
    pub fn toggle(&self) -> bool {
        self.raw() & 0x80 != 0
    }

    /// Return the NMT state (bits 6..0).
    pub fn state(&self) -> NmtState {
        NmtState::from(self.raw() & 0x7F)
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> Packet<T> {
    /// Set the NMT state and clear the toggle bit.
    pub fn set_state(&mut self, state: NmtState) {
        self.buffer.as_mut()[field::STATE] = u8::from(state) & 0x7F;
    }
}

/// A validated heartbeat (or boot-up message, state [`NmtState::BootUp`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct HeartbeatRepr {
    /// The producing node (from the COB-ID).
    pub node: NodeId,
    /// Its NMT state.
    pub state: NmtState,
}

impl HeartbeatRepr {
    /// Parse a checked packet produced by `node`.
    ///
    /// # Errors
    /// [`Error::ReservedBits`] if the toggle bit is set (a heartbeat leaves it 0).
    pub fn parse<T: AsRef<[u8]> + ?Sized>(
        node: NodeId,
        packet: &Packet<&T>,
    ) -> Result<HeartbeatRepr, Error> {
        if packet.toggle() {
            return Err(Error::ReservedBits(packet.raw()));
        }
        Ok(HeartbeatRepr {
            node,
            state: packet.state(),
        })
    }

    /// Return the payload length.
    pub const fn buffer_len(&self) -> usize {
        LEN
    }

    /// Write the state byte.
    pub fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(&self, packet: &mut Packet<T>) {
        packet.set_state(self.state);
    }

    /// Return the COB-ID this heartbeat is sent on.
    pub const fn cob_id(&self) -> CobId {
        CobId::heartbeat(self.node)
    }

    /// Decode a heartbeat frame (COB-ID 0x701..=0x77F).
    ///
    /// # Errors
    /// [`Error::UnexpectedCobId`] for another COB-ID, [`Error::WrongLength`],
    /// [`Error::ReservedBits`].
    pub fn from_frame<F: Frame>(frame: &F) -> Result<HeartbeatRepr, Error> {
        let (cob, data) = frame::cob_and_data(frame)?;
        match cob.function() {
            (FunctionCode::Heartbeat, Some(node)) => {
                HeartbeatRepr::parse(node, &Packet::new_checked(data)?)
            }
            _ => Err(Error::UnexpectedCobId(cob.raw())),
        }
    }

    /// Build the heartbeat frame.
    pub fn to_frame<F: Frame>(&self) -> F {
        let mut buf = [0; LEN];
        self.emit(&mut Packet::new_unchecked(&mut buf[..]));
        frame::classic(self.cob_id(), &buf)
    }
}

#[cfg(test)]
mod test {
    use super::*;
    use crate::frame::TestFrame;
    use proptest::prelude::*;

    static OPERATIONAL: [u8; 1] = [0x05];
    static BOOT_UP: [u8; 1] = [0x00];
    static GUARD_TOGGLED: [u8; 1] = [0x85];

    fn node(raw: u8) -> NodeId {
        NodeId::new(raw).unwrap()
    }

    /// Period 100 ms, phase 34 ms: before the first grid point the beat is at 34 ms, on a
    /// grid point the next one; a phase beyond the period wraps (134 ≡ 34).
    #[test]
    fn next_on_grid_keeps_the_phase() {
        use core::time::Duration;
        let ms = Duration::from_millis;
        let p = ms(100);
        assert_eq!(next_on_grid(ms(0), p, ms(34)), ms(34));
        assert_eq!(next_on_grid(ms(34), p, ms(34)), ms(134));
        assert_eq!(next_on_grid(ms(35), p, ms(34)), ms(134));
        assert_eq!(next_on_grid(ms(250), p, ms(134)), ms(334));
        assert_eq!(next_on_grid(ms(0), p, ms(0)), ms(100));
        assert_eq!(next_on_grid(ms(7), Duration::ZERO, ms(3)), ms(7));
    }

    #[test]
    fn test_deconstruct() {
        let packet = Packet::new_checked(&OPERATIONAL[..]).unwrap();
        assert_eq!(packet.state(), NmtState::Operational);
        assert!(!packet.toggle());
        let packet = Packet::new_checked(&GUARD_TOGGLED[..]).unwrap();
        assert_eq!(packet.state(), NmtState::Operational);
        assert!(packet.toggle());
    }

    #[test]
    fn test_construct() {
        let mut buf = [0xFF; 1];
        Packet::new_unchecked(&mut buf[..]).set_state(NmtState::BootUp);
        assert_eq!(buf, BOOT_UP);
    }

    #[test]
    fn test_parse() {
        let packet = Packet::new_checked(&OPERATIONAL[..]).unwrap();
        assert_eq!(
            HeartbeatRepr::parse(node(3), &packet),
            Ok(HeartbeatRepr {
                node: node(3),
                state: NmtState::Operational
            })
        );
        let packet = Packet::new_checked(&GUARD_TOGGLED[..]).unwrap();
        assert_eq!(
            HeartbeatRepr::parse(node(3), &packet),
            Err(Error::ReservedBits(0x85))
        );
    }

    #[test]
    fn test_emit() {
        let repr = HeartbeatRepr {
            node: node(1),
            state: NmtState::Operational,
        };
        let mut buf = [0; 1];
        repr.emit(&mut Packet::new_unchecked(&mut buf[..]));
        assert_eq!(buf, OPERATIONAL);
        let frame: TestFrame = repr.to_frame();
        assert_eq!(frame::frame_cob_id(&frame).unwrap().raw(), 0x701);
        assert_eq!(HeartbeatRepr::from_frame(&frame), Ok(repr));
    }

    #[test]
    fn bad_input() {
        let two: TestFrame = frame::classic(CobId::heartbeat(node(1)), &[0x05, 0x00]);
        assert_eq!(
            HeartbeatRepr::from_frame(&two),
            Err(Error::WrongLength {
                expected: 1,
                actual: 2
            })
        );
        let empty: TestFrame = frame::classic(CobId::heartbeat(node(1)), &[]);
        assert!(HeartbeatRepr::from_frame(&empty).is_err());
        let not_hb: TestFrame = frame::classic(CobId::new(0x700).unwrap(), &[0x05]);
        assert_eq!(
            HeartbeatRepr::from_frame(&not_hb),
            Err(Error::UnexpectedCobId(0x700))
        );
        let rtr = TestFrame::new_remote(embedded_can::StandardId::new(0x701).unwrap(), 1).unwrap();
        assert_eq!(HeartbeatRepr::from_frame(&rtr), Err(Error::RemoteFrame));
    }

    #[test]
    fn nmt_slave_state_machine() {
        use NmtCommand as C;
        use NmtState as S;
        let boot = S::BootUp.on_command(C::Start);
        assert_eq!(boot.state, S::BootUp, "Initialising ignores start");
        assert_eq!(S::BootUp.after_boot(), S::PreOperational);
        let table = [
            (S::PreOperational, C::Start, S::Operational),
            (S::PreOperational, C::Stop, S::Stopped),
            (S::PreOperational, C::EnterPreOperational, S::PreOperational),
            (S::Operational, C::Stop, S::Stopped),
            (S::Operational, C::EnterPreOperational, S::PreOperational),
            (S::Operational, C::Start, S::Operational),
            (S::Stopped, C::Start, S::Operational),
            (S::Stopped, C::EnterPreOperational, S::PreOperational),
            (S::Operational, C::Unknown(0x42), S::Operational),
        ];
        for (from, command, to) in table {
            let t = from.on_command(command);
            assert_eq!((t.state, t.reset), (to, None), "{from:?} + {command:?}");
        }
        for from in [S::PreOperational, S::Operational, S::Stopped, S::BootUp] {
            let t = from.on_command(C::ResetNode);
            assert_eq!((t.state, t.reset), (S::BootUp, Some(Reset::Application)));
            let t = from.on_command(C::ResetCommunication);
            assert_eq!((t.state, t.reset), (S::BootUp, Some(Reset::Communication)));
        }
        assert!(S::Operational.pdo_allowed());
        assert!(!S::PreOperational.pdo_allowed());
        assert!(!S::Stopped.sdo_allowed());
    }

    proptest! {
        #[test]
        fn round_trip(node_raw in 1u8..=127, state in 0u8..=0x7F) {
            let repr = HeartbeatRepr { node: node(node_raw), state: NmtState::from(state) };
            let frame: TestFrame = repr.to_frame();
            prop_assert_eq!(HeartbeatRepr::from_frame(&frame), Ok(repr));
            prop_assert_eq!(frame.data(), &[state][..]);
        }

        #[test]
        fn any_frame_is_total(raw in 0u16..=0x7FF, data in proptest::collection::vec(any::<u8>(), 0..=8)) {
            let frame: TestFrame = frame::classic(CobId::new(raw).unwrap(), &data);
            let _ = HeartbeatRepr::from_frame(&frame);
        }
    }
}
