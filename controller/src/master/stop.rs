//! The one owner of the run's stop (pure): the first cause wins, then the linger.
//!
//! Once a cause is set the loop commands zero and quick-stops the drive; [`Stop::ends`], asked
//! once per cycle before the SYNC, says when the run is over: at once when the drive's heartbeat
//! is lost (nothing is listening), as soon as the drive is at rest, or when the linger runs out.
//! Fatal bus errors end the run without a linger ([`Stop::end_now`]).

use protocol::NodeId;

use crate::control::supervisor::StopCause;

/// The stop of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct Stop {
    cause: Option<StopCause>,
    /// Cycles since the stop began.
    cycles: u32,
    /// How many cycles the drive gets to come to rest before the master gives up.
    linger_cycles: u32,
}

impl Stop {
    /// No stop yet; a stop lingers for at most `linger_cycles` cycles.
    pub fn new(linger_cycles: u32) -> Stop {
        Stop {
            cause: None,
            cycles: 0,
            linger_cycles,
        }
    }

    /// Stop for `cause` unless already stopping; true when this is the stop's cause.
    pub fn request(&mut self, cause: StopCause) -> bool {
        if self.cause.is_some() {
            return false;
        }
        self.cause = Some(cause);
        true
    }

    /// Whether a stop has begun.
    pub fn is_stopping(&self) -> bool {
        self.cause.is_some()
    }

    /// The cause, once stopping.
    pub fn cause(&self) -> Option<&StopCause> {
        self.cause.as_ref()
    }

    /// Count one more cycle of the stop; the cause when the run ends now: `drive` lost its
    /// heartbeat, the drive is `at_rest` after the quick stop, or the linger ran out.
    pub fn ends(&mut self, drive: NodeId, at_rest: bool) -> Option<StopCause> {
        let cause = self.cause.as_ref()?;
        self.cycles += 1;
        let drive_gone = matches!(cause, StopCause::HeartbeatLost { node } if *node == drive.get());
        (drive_gone || at_rest || self.cycles > self.linger_cycles).then(|| cause.clone())
    }

    /// End at once for `cause` (or the earlier cause): nothing can be sent any more.
    pub fn end_now(&mut self, cause: StopCause) -> StopCause {
        self.request(cause);
        self.cause.clone().expect("just set")
    }
}

#[cfg(test)]
mod test {
    use super::*;

    fn id(n: u8) -> NodeId {
        NodeId::new(n).unwrap()
    }

    #[test]
    fn the_first_cause_wins() {
        let mut stop = Stop::new(3);
        assert!(stop.ends(id(1), true).is_none(), "no stop, no end");
        assert!(stop.request(StopCause::Requested));
        assert!(!stop.request(StopCause::HeartbeatLost { node: 1 }));
        assert_eq!(stop.cause(), Some(&StopCause::Requested));
        assert_eq!(
            stop.end_now(StopCause::BusFailure { reason: "x".into() }),
            StopCause::Requested
        );
    }

    #[test]
    fn lingers_until_at_rest_or_the_linger_runs_out() {
        let mut stop = Stop::new(2);
        stop.request(StopCause::Requested);
        assert_eq!(stop.ends(id(1), false), None);
        assert_eq!(stop.ends(id(1), false), None);
        assert_eq!(stop.ends(id(1), false), Some(StopCause::Requested));
        let mut stop = Stop::new(50);
        stop.request(StopCause::Requested);
        assert_eq!(stop.ends(id(1), true), Some(StopCause::Requested));
    }

    #[test]
    fn a_lost_drive_ends_at_once_another_node_lingers() {
        let mut stop = Stop::new(50);
        stop.request(StopCause::HeartbeatLost { node: 2 });
        assert_eq!(stop.ends(id(1), false), None);
        let mut stop = Stop::new(50);
        stop.request(StopCause::HeartbeatLost { node: 1 });
        assert_eq!(
            stop.ends(id(1), false),
            Some(StopCause::HeartbeatLost { node: 1 })
        );
    }
}
