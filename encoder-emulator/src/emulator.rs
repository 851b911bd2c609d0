//! Both encoder nodes of the rig in one process, fed by the true plant state.

use std::fmt;
use std::time::Duration;

use bus::Filter;
use embedded_can::Frame;
use emulator::NodeOutput;
use protocol::id::{CobId, FunctionCode};
use protocol::plant_link::PlantState;
use slave::Disposition;

use crate::node::{CoordinateTruth, EncoderNode, NodeStats};
use crate::setup::Setup;

/// What the emulator counted (logged at exit).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct EncoderCounters {
    /// Control-bus frames for an encoder node that failed to decode.
    pub malformed: u64,
    /// Control-bus frames for an encoder node not processed in its NMT state.
    pub ignored_in_state: u64,
    /// Control-bus frames for neither node, other than NMT commands to other nodes and
    /// heartbeats (kernel filters normally keep them out).
    pub unexpected: u64,
    /// Plant states received.
    pub plant_states: u64,
    /// Plant-link frames that are not a valid plant state.
    pub plant_link_malformed: u64,
}

impl fmt::Display for EncoderCounters {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "malformed={} ignored_in_state={} unexpected={} plant_states={} plant_link_malformed={}",
            self.malformed,
            self.ignored_in_state,
            self.unexpected,
            self.plant_states,
            self.plant_link_malformed
        )
    }
}

/// True for traffic every node sees and may ignore: NMT commands to other nodes and heartbeats
/// of nodes not consumed.
fn is_broadcast<F: Frame>(frame: &F) -> bool {
    match protocol::frame::frame_cob_id(frame) {
        Ok(cob) => matches!(
            cob.function().0,
            FunctionCode::Nmt | FunctionCode::Heartbeat
        ),
        Err(_) => false,
    }
}

/// The cart (or arm) and pendulum encoder nodes. Pure: time and frames are arguments.
#[derive(Debug, Clone)]
pub struct Emulator {
    cart: EncoderNode,
    pendulum: EncoderNode,
    /// The SYNC the TPDOs answer.
    sync_cob_id: CobId,
    /// The control-bus frames on which a node samples its position.
    sampling: Vec<Filter>,
    /// How long an answer may wait for the plant states of its instant: a quarter of the
    /// sample period, which leaves the controller three quarters of its cycle.
    plant_link_wait: Duration,
    counters: EncoderCounters,
}

impl Emulator {
    /// Both nodes, not booted yet, on the default SYNC COB-ID.
    pub fn new(setup: &Setup) -> Emulator {
        let mut emulator = Emulator {
            cart: EncoderNode::new(&setup.cart, setup),
            pendulum: EncoderNode::new(&setup.pendulum, setup),
            sync_cob_id: CobId::SYNC,
            sampling: Vec::new(),
            plant_link_wait: setup.sample_period / 4,
            counters: EncoderCounters::default(),
        };
        emulator.sampling = emulator.sampling_filters();
        emulator
    }

    /// The same nodes answering the SYNC with `cob_id` (`catalogue.sync.cob_id`).
    pub fn with_sync_cob_id(mut self, cob_id: CobId) -> Emulator {
        self.sync_cob_id = cob_id;
        self.sampling = self.sampling_filters();
        self
    }

    /// The control-bus frames on which a node samples its position: NMT commands (a reset),
    /// SYNC (the TPDOs) and its SDO requests (a read of 0x6004, a preset).
    pub fn sampling_filters(&self) -> Vec<Filter> {
        let mut filters = vec![
            Filter::standard(CobId::NMT.raw()),
            Filter::standard(self.sync_cob_id.raw()),
        ];
        for node in [&self.cart, &self.pendulum] {
            filters.push(Filter::standard(CobId::sdo_rx(node.slave().node()).raw()));
        }
        filters
    }

    /// True if a node samples its position while handling `frame`.
    pub fn samples_on(&self, frame: &bus::Frame) -> bool {
        Filter::list_matches(Some(&self.sampling), frame)
    }

    /// How long past a sampling instant an answer may wait for the plant states of that
    /// instant (a quarter of the sample period).
    pub fn plant_link_wait(&self) -> Duration {
        self.plant_link_wait
    }

    /// True if a poll may sample: a TPDO goes on its own event timer.
    pub fn samples_on_poll(&self) -> bool {
        self.cart.sends_on_timer() || self.pendulum.sends_on_timer()
    }

    /// Return the cart (or arm) encoder.
    pub fn cart(&self) -> &EncoderNode {
        &self.cart
    }

    /// Return the pendulum encoder.
    pub fn pendulum(&self) -> &EncoderNode {
        &self.pendulum
    }

    /// Return the counters.
    pub fn counters(&self) -> EncoderCounters {
        self.counters
    }

    /// Return the per-node counters.
    pub fn node_stats(&self) -> [NodeStats; 2] {
        [self.cart.stats(), self.pendulum.stats()]
    }

    /// Send both boot-up messages.
    pub fn boot<F: Frame>(&mut self, now: Duration, out: &mut NodeOutput<F>) {
        out.control.extend(self.cart.boot(now));
        out.control.extend(self.pendulum.boot(now));
    }

    /// Process a control-bus frame received at `now`.
    pub fn handle_control<F: Frame>(&mut self, now: Duration, frame: &F, out: &mut NodeOutput<F>) {
        let cart = self.cart.handle_frame(now, frame);
        let pendulum = self.pendulum.handle_frame(now, frame);
        let dispositions = [cart.disposition, pendulum.disposition];
        if dispositions.contains(&Disposition::Malformed) {
            self.counters.malformed += 1;
        } else if dispositions.contains(&Disposition::IgnoredInState) {
            self.counters.ignored_in_state += 1;
        } else if dispositions == [Disposition::NotMine; 2] && !is_broadcast(frame) {
            self.counters.unexpected += 1;
        }
        out.control.extend(cart.frames);
        out.control.extend(pendulum.frames);
    }

    /// Process a plant-link frame whose state was true at `now`.
    pub fn handle_plant_link<F: Frame>(&mut self, now: Duration, frame: &F) {
        match PlantState::from_frame(frame) {
            Ok(state) => self.on_plant_state(now, &state),
            Err(_) => self.counters.plant_link_malformed += 1,
        }
    }

    /// Take a plant state true at `now`.
    pub fn on_plant_state(&mut self, now: Duration, state: &PlantState) {
        self.counters.plant_states += 1;
        let coordinate = |i: usize| CoordinateTruth {
            at: now,
            position: state.position[i],
            velocity: state.velocity[i],
            acceleration: f64::from(state.acceleration[i]),
        };
        self.cart.on_truth(coordinate(0));
        self.pendulum.on_truth(coordinate(1));
    }

    /// Run both nodes' timers.
    pub fn poll<F: Frame>(&mut self, now: Duration, out: &mut NodeOutput<F>) {
        out.control.extend(self.cart.poll(now).frames);
        out.control.extend(self.pendulum.poll(now).frames);
    }

    /// Return when [`Emulator::poll`] must next run.
    pub fn next_deadline(&self) -> Option<Duration> {
        [self.cart.next_deadline(), self.pendulum.next_deadline()]
            .into_iter()
            .flatten()
            .min()
    }
}
