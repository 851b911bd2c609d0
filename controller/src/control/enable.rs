//! The CiA 402 enable sequence as the master drives it (pure).
//!
//! The drive's statusword says where its state machine is; the master answers each cycle with
//! the controlword that moves it one transition closer to operation enabled. This unit owns the
//! choice of that controlword and the notion of a drive at rest; it never sends anything.

use protocol::cia402::{self, Controlword, State};

/// The controlword of each cycle while the drive is being enabled.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnableSequence {
    /// The controlword sent last (any phase): the transitions depend on it.
    previous: Controlword,
}

impl Default for EnableSequence {
    fn default() -> Self {
        EnableSequence::new()
    }
}

impl EnableSequence {
    /// A sequence that has sent nothing yet (as if voltage were disabled).
    pub fn new() -> Self {
        EnableSequence {
            previous: Controlword::disable_voltage(),
        }
    }

    /// Return the controlword that moves a drive in `state` toward operation enabled;
    /// shutdown while its state is unknown.
    pub fn command(&self, state: Option<State>) -> Controlword {
        state
            .and_then(|s| cia402::next_command(s, State::OperationEnabled, self.previous))
            .unwrap_or(Controlword::shutdown())
    }

    /// Note the controlword that went out this cycle.
    pub fn sent(&mut self, controlword: Controlword) {
        self.previous = controlword;
    }
}

/// Return the state in which the loop may start: operation enabled, or switched on for a dry
/// run (which never enables the drive).
pub fn ready_state(dry_run: bool) -> State {
    if dry_run {
        State::SwitchedOn
    } else {
        State::OperationEnabled
    }
}

/// Whether a drive in `state` moving at `velocity_si` is at rest: not moving and not able to
/// move (disabled, switched on without operation, or faulted).
pub fn at_rest(state: Option<State>, velocity_si: f64) -> bool {
    velocity_si.abs() < 1e-4
        && matches!(
            state,
            Some(
                State::SwitchOnDisabled | State::ReadyToSwitchOn | State::SwitchedOn | State::Fault
            )
        )
}

#[cfg(test)]
mod test {
    use super::*;

    #[test]
    fn walks_a_disabled_drive_to_operation_enabled() {
        let mut seq = EnableSequence::new();
        assert_eq!(seq.command(None), Controlword::shutdown());
        let mut state = State::SwitchOnDisabled;
        let mut words = Vec::new();
        for _ in 0..3 {
            let cw = seq.command(Some(state));
            seq.sent(cw);
            words.push(cw);
            state = match state {
                State::SwitchOnDisabled => State::ReadyToSwitchOn,
                State::ReadyToSwitchOn => State::SwitchedOn,
                _ => State::OperationEnabled,
            };
        }
        assert_eq!(
            words,
            [
                Controlword::shutdown(),
                Controlword::switch_on(),
                Controlword::enable_operation()
            ]
        );
    }

    #[test]
    fn rest_needs_standstill_and_a_state_without_torque() {
        assert!(at_rest(Some(State::SwitchOnDisabled), 0.0));
        assert!(!at_rest(Some(State::SwitchOnDisabled), 0.01));
        assert!(!at_rest(Some(State::QuickStopActive), 0.0));
        assert!(!at_rest(None, 0.0));
        assert_eq!(ready_state(true), State::SwitchedOn);
        assert_eq!(ready_state(false), State::OperationEnabled);
    }
}
