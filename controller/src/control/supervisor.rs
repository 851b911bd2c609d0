//! The supervisor: decides, once per cycle, whether the loop must stop and why (pure).
//!
//! A stop is a safe stop: the loop commands zero, quick-stops and disables the drive, keeps NMT
//! up and reports the cause. Every cause has a bound that the tests check.

use std::fmt;

/// Why the loop stopped.
#[derive(Debug, Clone, PartialEq)]
pub enum StopCause {
    /// SIGINT/SIGTERM or the end of the run: not a fault.
    Requested,
    /// No fresh frame from an encoder for more than the allowed cycles.
    StaleEncoder { node: u8, cycles: u32 },
    /// The pendulum left the balancing range.
    AngleLimit { angle_deg: f64, limit_deg: f64 },
    /// The cart (or arm) passed the soft travel limit.
    TravelLimit { position: f64, limit: f64 },
    /// The drive reported a fault state.
    DriveFault { statusword: u16 },
    /// A node sent an emergency message.
    Emergency { node: u8, code: u16 },
    /// A node's heartbeat stopped.
    HeartbeatLost { node: u8 },
    /// A node rebooted (boot-up seen while running).
    NodeRebooted { node: u8 },
    /// The bus went bus-off or the interface failed.
    BusFailure { reason: String },
    /// The drive did not reach operation enabled in time after the nodes were started.
    EnableTimeout {
        node: u8,
        timeout_ms: u32,
        /// The drive's last reported state (`None`: it never reported one).
        state: Option<protocol::cia402::State>,
    },
    /// The identification experiment ran to its end: not a fault.
    ExperimentDone,
    /// The identification experiment could not go on (the rig did not move, left its travel).
    Experiment { reason: String },
}

impl StopCause {
    /// A fault stop (exit code 1) as opposed to a requested one (exit code 0).
    pub fn is_fault(&self) -> bool {
        !matches!(self, StopCause::Requested | StopCause::ExperimentDone)
    }

    /// A short machine-readable name (telemetry column, logs).
    pub fn name(&self) -> &'static str {
        match self {
            StopCause::Requested => "requested",
            StopCause::StaleEncoder { .. } => "stale-encoder",
            StopCause::AngleLimit { .. } => "angle-limit",
            StopCause::TravelLimit { .. } => "travel-limit",
            StopCause::DriveFault { .. } => "drive-fault",
            StopCause::Emergency { .. } => "emergency",
            StopCause::HeartbeatLost { .. } => "heartbeat-lost",
            StopCause::NodeRebooted { .. } => "node-rebooted",
            StopCause::BusFailure { .. } => "bus-failure",
            StopCause::EnableTimeout { .. } => "enable-timeout",
            StopCause::ExperimentDone => "experiment-done",
            StopCause::Experiment { .. } => "experiment",
        }
    }
}

impl fmt::Display for StopCause {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            StopCause::Requested => write!(f, "stop requested"),
            StopCause::StaleEncoder { node, cycles } => {
                write!(f, "encoder node {node}: no position for {cycles} cycles")
            }
            StopCause::AngleLimit {
                angle_deg,
                limit_deg,
            } => {
                write!(f, "pendulum angle {angle_deg:.1}° beyond ±{limit_deg}°")
            }
            StopCause::TravelLimit { position, limit } => {
                write!(f, "position {position:.4} beyond the soft limit ±{limit}")
            }
            StopCause::DriveFault { statusword } => {
                write!(f, "drive in fault (statusword 0x{statusword:04X})")
            }
            StopCause::Emergency { node, code } => {
                write!(f, "node {node}: emergency 0x{code:04X}")
            }
            StopCause::HeartbeatLost { node } => write!(f, "node {node}: heartbeat lost"),
            StopCause::NodeRebooted { node } => write!(f, "node {node}: rebooted"),
            StopCause::BusFailure { reason } => write!(f, "bus failure: {reason}"),
            StopCause::ExperimentDone => write!(f, "identification experiment complete"),
            StopCause::Experiment { reason } => write!(f, "identification: {reason}"),
            StopCause::EnableTimeout {
                node,
                timeout_ms,
                state,
            } => {
                write!(
                    f,
                    "node {node}: drive did not reach operation enabled within {timeout_ms} ms ("
                )?;
                match state {
                    Some(state) => write!(f, "state {state})"),
                    None => write!(f, "no statusword)"),
                }
            }
        }
    }
}

/// Limits the supervisor enforces.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Encoder data older than this many cycles stops the loop.
    pub stale_cycles: u32,
    /// |pendulum angle| limit, in degrees (not enforced while swinging up).
    pub angle_limit_deg: f64,
    /// |position| soft limit (m for the cart, rad for the rotary arm).
    pub soft_limit: f64,
}

/// What the supervisor looks at in one cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    /// Cycles since each encoder's last fresh frame: (node, cycles).
    pub encoder_age: [(u8, u32); 2],
    /// Estimated pendulum angle from upright, in rad.
    pub angle_rad: f64,
    /// Estimated position (m or rad).
    pub position: f64,
    /// Whether the balancing controller is in charge (angle limit applies).
    pub balancing: bool,
}

/// Check one cycle's observation against the limits.
///
/// When several limits are broken at once the cause is the first in this order: a stale
/// encoder, the angle limit (only while balancing), the travel limit.
pub fn check(limits: &Limits, obs: &Observation) -> Option<StopCause> {
    for (node, age) in obs.encoder_age {
        if age > limits.stale_cycles {
            return Some(StopCause::StaleEncoder { node, cycles: age });
        }
    }
    let angle_deg = obs.angle_rad.to_degrees();
    if obs.balancing && angle_deg.abs() > limits.angle_limit_deg {
        return Some(StopCause::AngleLimit {
            angle_deg,
            limit_deg: limits.angle_limit_deg,
        });
    }
    if obs.position.abs() > limits.soft_limit {
        return Some(StopCause::TravelLimit {
            position: obs.position,
            limit: limits.soft_limit,
        });
    }
    None
}

#[cfg(test)]
mod test {
    use super::*;

    const LIMITS: Limits = Limits {
        stale_cycles: 2,
        angle_limit_deg: 30.0,
        soft_limit: 0.45,
    };

    fn obs() -> Observation {
        Observation {
            encoder_age: [(2, 0), (3, 0)],
            angle_rad: 0.0,
            position: 0.0,
            balancing: true,
        }
    }

    #[test]
    fn stale_encoder_wins_over_angle_and_travel() {
        let mut o = obs();
        o.encoder_age[1].1 = 3;
        o.angle_rad = 1.0;
        o.position = 1.0;
        assert_eq!(
            check(&LIMITS, &o),
            Some(StopCause::StaleEncoder { node: 3, cycles: 3 })
        );
        o.encoder_age[1].1 = 0;
        assert!(matches!(
            check(&LIMITS, &o),
            Some(StopCause::AngleLimit { .. })
        ));
    }

    #[test]
    fn quiet_when_within_limits() {
        assert_eq!(check(&LIMITS, &obs()), None);
    }

    #[test]
    fn stale_after_more_than_the_allowed_cycles() {
        let mut o = obs();
        o.encoder_age[1].1 = 2;
        assert_eq!(check(&LIMITS, &o), None);
        o.encoder_age[1].1 = 3;
        assert_eq!(
            check(&LIMITS, &o),
            Some(StopCause::StaleEncoder { node: 3, cycles: 3 })
        );
    }

    #[test]
    fn angle_limit_only_while_balancing() {
        let mut o = obs();
        o.angle_rad = 31f64.to_radians();
        assert!(matches!(
            check(&LIMITS, &o),
            Some(StopCause::AngleLimit { .. })
        ));
        o.balancing = false;
        assert_eq!(check(&LIMITS, &o), None);
    }

    #[test]
    fn travel_limit() {
        let mut o = obs();
        o.position = -0.46;
        assert!(matches!(
            check(&LIMITS, &o),
            Some(StopCause::TravelLimit { .. })
        ));
        assert!(check(&LIMITS, &o).unwrap().is_fault());
    }
}
