//! The drive as the emulators' shell serves it: the configuration checks, the receive
//! filters, and [`Node`] for [`DriveNode`]. The shell ([`emulator::serve`]) owns the loop.

use std::fmt;
use std::time::Duration;

use bus::{Filter, Frame};
use emulator::{Node, NodeOutput};
use protocol::catalogue::Catalogue;
use protocol::cia402::State;
use protocol::id::CobId;
use rig::{Config, ConfigError};

use crate::node::{DriveCounters, DriveNode};

/// The highest physics rate the loop accepts, Hz (one step every 10 µs).
pub const MAX_PHYSICS_RATE_HZ: f64 = 100_000.0;

/// What the drive reports at exit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveReport {
    /// The node's frame counters.
    pub counters: DriveCounters,
    /// Physics steps taken.
    pub physics_steps: u64,
    /// The CiA 402 state at the end.
    pub final_state: State,
}

impl fmt::Display for DriveReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}, physics steps {}, final state {:?}",
            self.counters, self.physics_steps, self.final_state
        )
    }
}

impl fmt::Display for DriveCounters {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "malformed {}, ignored in state {}, unknown NMT {}, unexpected {}, foreign {}, \
             RPDOs refused {}, SDO requests {} (aborted {}), RPDO timeouts {}, \
             heartbeat losses {}, travel limit faults {}, TPDO failures {}",
            self.malformed,
            self.ignored_in_state,
            self.unknown_nmt,
            self.unexpected,
            self.foreign,
            self.rpdo_refused,
            self.sdo_requests,
            self.sdo_aborts,
            self.rpdo_timeouts,
            self.heartbeat_losses,
            self.travel_limit_faults,
            self.tpdo_failures
        )
    }
}

/// Check what the rig configuration cannot check for the drive alone.
///
/// # Errors
/// The first unusable value, named by its TOML key.
pub fn validate(config: &Config) -> Result<(), ConfigError> {
    config
        .catalogue
        .validate()
        .map_err(|e| ConfigError(e.to_string()))?;
    let rotary = config.plant.kind == rig::PlantKind::Rotary;
    let wanted = if rotary {
        protocol::od::TARGET_VOLTAGE.var()
    } else {
        protocol::od::TARGET_VELOCITY.var()
    };
    let target = config.catalogue.drive_target_object();
    if target != Some(wanted) {
        return Err(ConfigError(format!(
            "catalogue.drive_rpdo1.mapping: the {} drive takes its target in {wanted}, the \
             mapping has {}",
            if rotary { "rotary" } else { "cart" },
            target.map_or_else(|| "none".to_owned(), |a| a.to_string())
        )));
    }
    if !rotary && config.drive.mode == rig::DriveMode::Voltage {
        return Err(ConfigError(
            "drive.mode = \"voltage\": the cart plant needs a velocity mode \
             (\"cyclic-synchronous-velocity\" or \"profile-velocity\")"
                .to_owned(),
        ));
    }
    let rate = config.drive.physics_rate_hz;
    if rate > MAX_PHYSICS_RATE_HZ {
        return Err(ConfigError(format!(
            "drive.physics_rate_hz = {rate}: must be at most {MAX_PHYSICS_RATE_HZ} Hz"
        )));
    }
    Ok(())
}

/// The control-bus frames the drive listens to: NMT, SYNC, its SDO and RPDO, heartbeats.
pub fn control_filters(c: &Catalogue) -> Vec<Filter> {
    vec![
        Filter::standard(CobId::NMT.raw()),
        Filter::standard(c.sync.cob_id.raw()),
        Filter::standard(CobId::sdo_rx(c.nodes.drive).raw()),
        Filter::standard(c.drive_rpdo1_cob_id().raw()),
        // Heartbeats: the controller's, and any other a master configures over SDO.
        Filter::standard_masked(0x700, 0x780),
    ]
}

/// The drive for a rig configuration, powered on, not booted.
///
/// # Errors
/// The first unusable value, named by its TOML key ([`validate`]).
pub fn node(config: &Config) -> Result<DriveNode, ConfigError> {
    validate(config)?;
    Ok(DriveNode::new(config))
}

impl Node for DriveNode {
    type Report = DriveReport;
    const NAME: &'static str = "drive emulator";

    fn control_filters(&self) -> Vec<Filter> {
        control_filters(self.catalogue())
    }

    fn boot(&mut self, now: Duration, out: &mut NodeOutput) {
        DriveNode::boot(self, now, out);
    }

    fn handle(&mut self, now: Duration, frame: &Frame, out: &mut NodeOutput) {
        self.handle_frame(now, frame, out);
    }

    fn poll(&mut self, now: Duration, out: &mut NodeOutput) {
        DriveNode::poll(self, now, out);
    }

    fn next_deadline(&self) -> Option<Duration> {
        DriveNode::next_deadline(self)
    }

    fn shutdown(&mut self, now: Duration, out: &mut NodeOutput) {
        DriveNode::shutdown(self, now, out);
    }

    fn report(&self) -> DriveReport {
        DriveReport {
            counters: self.counters(),
            physics_steps: self.simulator().steps(),
            final_state: self.state(),
        }
    }

    fn step_on_demand(&mut self) {
        DriveNode::step_on_demand(self, true);
    }
}
