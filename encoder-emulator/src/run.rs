//! The encoders as the emulators' shell serves them: the receive filters, the frames they
//! sample on, and [`Node`] for [`Emulator`]. The shell ([`emulator::serve`]) owns the loop.

use std::fmt;
use std::time::Duration;

use bus::{Filter, Frame};
use emulator::{Node, NodeOutput};
use protocol::plant_link::{PLANT_STATE_ID, PlantState};
use rig::{Config, ConfigError};

use crate::emulator::{Emulator, EncoderCounters};
use crate::node::NodeStats;
use crate::setup::Setup;

/// What the encoders report at exit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct EncoderReport {
    /// Frame counters of the pair.
    pub counters: EncoderCounters,
    /// Cart (or arm) encoder, pendulum encoder.
    pub nodes: [NodeStats; 2],
}

impl fmt::Display for EncoderReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let [cart, pendulum] = self.nodes;
        write!(
            f,
            "{} cart_tpdos={} pendulum_tpdos={} suppressed={}",
            self.counters,
            cart.tpdos_sent,
            pendulum.tpdos_sent,
            cart.tpdos_suppressed + pendulum.tpdos_suppressed
        )
    }
}

/// The control-bus frames the encoders listen to: those they sample on, and heartbeats (for
/// a consumer configured over SDO).
pub fn control_filters(emulator: &Emulator) -> Vec<Filter> {
    let mut filters = emulator.sampling_filters();
    filters.push(Filter::standard_masked(0x700, 0x780));
    filters
}

/// Both encoders for a rig configuration, powered on, not booted.
///
/// # Errors
/// The first unusable value, named by its TOML key.
pub fn node(config: &Config) -> Result<Emulator, ConfigError> {
    let setup = Setup::from_config(config)?;
    Ok(Emulator::new(&setup).with_sync_cob_id(config.catalogue.sync.cob_id))
}

impl Node for Emulator {
    type Report = EncoderReport;
    const NAME: &'static str = "encoder emulator";

    fn control_filters(&self) -> Vec<Filter> {
        control_filters(self)
    }

    fn plant_link_filters(&self) -> Vec<Filter> {
        vec![Filter::standard(PLANT_STATE_ID.raw())]
    }

    fn boot(&mut self, now: Duration, out: &mut NodeOutput) {
        Emulator::boot(self, now, out);
    }

    fn handle(&mut self, now: Duration, frame: &Frame, out: &mut NodeOutput) {
        self.handle_control(now, frame, out);
    }

    fn handle_plant_link(&mut self, now: Duration, frame: &Frame, _out: &mut NodeOutput) {
        Emulator::handle_plant_link(self, now, frame);
    }

    fn poll(&mut self, now: Duration, out: &mut NodeOutput) {
        Emulator::poll(self, now, out);
    }

    fn next_deadline(&self) -> Option<Duration> {
        Emulator::next_deadline(self)
    }

    fn report(&self) -> EncoderReport {
        EncoderReport {
            counters: self.counters(),
            nodes: self.node_stats(),
        }
    }

    fn samples_on(&self, frame: &Frame) -> bool {
        Emulator::samples_on(self, frame)
    }

    fn plant_link_wait(&self) -> Duration {
        Emulator::plant_link_wait(self)
    }

    fn samples_on_poll(&self) -> bool {
        Emulator::samples_on_poll(self)
    }

    fn take_plant_state(&mut self, at: Duration, state: &PlantState) {
        self.on_plant_state(at, state);
    }
}
