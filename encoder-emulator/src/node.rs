//! One CiA 406 encoder node: the slave core, its dictionary, and the sampling of the true state.

use std::time::Duration;

use embedded_can::Frame;
use protocol::cia406::{
    CYCLIC_TIMER, MEASURING_UNITS_PER_REVOLUTION, OPERATING_PARAMETERS, OperatingParameters,
    POSITION_VALUE, PRESET_VALUE, TOTAL_MEASURING_RANGE,
};
use protocol::id::CobId;
use protocol::od::{ObjectAddr, TPDO1_COMMUNICATION, pdo_communication};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use rig::EncoderRole;
use slave::pdo::{self, Direction, PdoParams, transmission};
use slave::{
    CommunicationConfig, Dictionary, Entry, Event, Identity, NmtState, Reset, Slave, SlaveOutput,
    Value, insert_communication_objects,
};

use crate::counter::{Counter, Scale};
use crate::faults::FaultScript;
use crate::setup::{EncoderSetup, Setup};

/// The longest time a plant state is extrapolated with its rates. Beyond it the plant link
/// is taken as stalled and the position held, as a real encoder on a stopped axis reads.
pub const MAX_EXTRAPOLATION: Duration = Duration::from_millis(50);

pub use protocol::devices::VENDOR_ID;
/// Product code in 0x1018 of the emulated encoders.
pub const PRODUCT_CODE: u32 = 0x0406;

const TPDO1_TRANSMISSION_TYPE: ObjectAddr =
    TPDO1_COMMUNICATION.sub(pdo_communication::TRANSMISSION_TYPE);
const TPDO1_EVENT_TIMER: ObjectAddr = TPDO1_COMMUNICATION.sub(pdo_communication::EVENT_TIMER);

/// The latest true state of the encoder's coordinate, with the instant it was true.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CoordinateTruth {
    /// When the state was true (the node's time base): the plant-link frame's stamp, or its
    /// receive time when it carries none.
    pub at: Duration,
    /// The coordinate, in m or rad.
    pub position: f64,
    /// Its rate, in m/s or rad/s.
    pub velocity: f64,
    /// The rate of `velocity`, in m/s² or rad/s² (0 when the publisher did not say).
    pub acceleration: f64,
}

impl CoordinateTruth {
    /// The coordinate extrapolated to `t` to second order, at most [`MAX_EXTRAPOLATION`]
    /// forward (or back).
    ///
    /// The second-order term matters: a drive publishing every 10 ms is sampled up to 10 ms
    /// after its state, and a servo that has just been given a new command changes its
    /// velocity by a good part of that command in that time. Read to first order, the cart
    /// came out tens of micrometres ahead of or behind where it was, with the sign of the last
    /// command's change: a phantom lead at half the sample rate that a stiff loop amplified
    /// into an oscillation there.
    pub fn at(&self, t: Duration) -> f64 {
        let dt = if t >= self.at {
            (t - self.at).min(MAX_EXTRAPOLATION).as_secs_f64()
        } else {
            -(self.at - t).min(MAX_EXTRAPOLATION).as_secs_f64()
        };
        self.position + (self.velocity + 0.5 * self.acceleration * dt) * dt
    }
}

/// What one node counted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct NodeStats {
    /// TPDOs sent.
    pub tpdos_sent: u64,
    /// TPDOs not sent because of a scripted silent fault.
    pub tpdos_suppressed: u64,
    /// Samples taken while no plant state had been received.
    pub samples_without_truth: u64,
}

/// A CiA 406 encoder node. Pure: time and frames are arguments.
#[derive(Debug, Clone)]
pub struct EncoderNode {
    role: EncoderRole,
    slave: Slave<Dictionary>,
    counter: Counter,
    faults: FaultScript,
    rng: ChaCha8Rng,
    noise: Option<Normal<f64>>,
    latency: Duration,
    truth: Option<CoordinateTruth>,
    started: Option<Duration>,
    jumps_applied_until_s: f64,
    frozen: Option<u32>,
    stats: NodeStats,
}

/// Build the object dictionary of an encoder.
pub fn dictionary(encoder: &EncoderSetup, heartbeat_period_ms: u16) -> Dictionary {
    let mut od = Dictionary::new();
    insert_communication_objects(
        &mut od,
        &CommunicationConfig {
            node: encoder.node,
            identity: Identity {
                device_type: encoder.device_type,
                vendor_id: VENDOR_ID,
                product_code: PRODUCT_CODE,
                revision: 1,
                serial: u32::from(encoder.node.get()),
                device_name: if encoder.scale.is_rotary() {
                    protocol::devices::ROTARY_ENCODER_NAME
                } else {
                    protocol::devices::LINEAR_ENCODER_NAME
                },
                hardware_version: protocol::devices::HARDWARE_VERSION,
                software_version: protocol::devices::SOFTWARE_VERSION,
            },
            heartbeat_period_ms,
            consumers: Vec::new(),
            consumer_slots: 2,
        },
    );
    let (resolution, range) = match encoder.scale {
        // Rig convention for the linear encoder: 0x6001 is the measuring step in nm.
        Scale::Linear { step_m } => ((step_m * 1e9).round() as u32, 0),
        Scale::Rotary {
            counts_per_rev,
            total_range,
        } => (counts_per_rev, total_range),
    };
    let (position, preset, range_access) = if encoder.scale.is_rotary() {
        (
            Entry::ro(Value::U32(0)).mappable(),
            preset_entry(range),
            // The measuring range of a rotary encoder may be set while pre-operational.
            Entry::rw(Value::U32(range)).pre_operational_only(),
        )
    } else {
        (
            Entry::ro(Value::I32(0)).mappable(),
            Entry::rw(Value::I32(0)),
            Entry::ro(Value::U32(range)),
        )
    };
    let cyclic_ms = if encoder.tpdo_transmission_type >= transmission::EVENT_MANUFACTURER {
        encoder.tpdo_event_timer_ms
    } else {
        0
    };
    od.insert(
        OPERATING_PARAMETERS.var(),
        Entry::rw(Value::U16(0)).range(0.0, f64::from(OperatingParameters::CODE_SEQUENCE)),
    )
    .insert(
        MEASURING_UNITS_PER_REVOLUTION.var(),
        Entry::ro(Value::U32(resolution)),
    )
    .insert(TOTAL_MEASURING_RANGE.var(), range_access)
    .insert(PRESET_VALUE.var(), preset)
    .insert(POSITION_VALUE.var(), position)
    .insert(CYCLIC_TIMER.var(), Entry::rw(Value::U16(cyclic_ms)));
    pdo::insert(
        &mut od,
        Direction::Transmit,
        1,
        PdoParams {
            cob_id: encoder.tpdo_cob_id,
            valid: true,
            transmission_type: encoder.tpdo_transmission_type,
            event_timer_ms: encoder.tpdo_event_timer_ms,
        },
        encoder.tpdo_mapping.entries(),
    );
    od
}

/// The preset entry of a rotary encoder: a value inside the measuring range `0..range`.
fn preset_entry(range: u32) -> Entry {
    let top = match range {
        0 => f64::from(u32::MAX),
        range => f64::from(range - 1),
    };
    Entry::rw(Value::U32(0)).range(0.0, top)
}

impl EncoderNode {
    /// A node for `encoder`, with the common settings of `setup`; not booted yet.
    pub fn new(encoder: &EncoderSetup, setup: &Setup) -> EncoderNode {
        let role_salt: u64 = match encoder.role {
            EncoderRole::Cart => 0x6361_7274,
            EncoderRole::Pendulum => 0x7065_6e64,
        };
        EncoderNode {
            role: encoder.role,
            slave: Slave::new(encoder.node, dictionary(encoder, setup.heartbeat_period_ms))
                .with_heartbeat_phase(setup.heartbeat_phase),
            counter: Counter::new(encoder.scale).mounted(encoder.direction),
            faults: FaultScript::new(encoder.role, &setup.faults),
            rng: ChaCha8Rng::seed_from_u64(setup.seed ^ role_salt),
            noise: (encoder.noise_counts > 0.0)
                .then(|| Normal::new(0.0, encoder.noise_counts).ok())
                .flatten(),
            latency: setup.sample_latency,
            truth: None,
            started: None,
            jumps_applied_until_s: f64::NEG_INFINITY,
            frozen: None,
            stats: NodeStats::default(),
        }
    }

    /// Return the role.
    pub fn role(&self) -> EncoderRole {
        self.role
    }

    /// Return the slave (state, dictionary, counters).
    pub fn slave(&self) -> &Slave<Dictionary> {
        &self.slave
    }

    /// Return the counters.
    pub fn stats(&self) -> NodeStats {
        self.stats
    }

    /// Return the position value last sampled (0x6004, wire bits).
    pub fn position_value(&self) -> u32 {
        self.slave
            .od()
            .get(POSITION_VALUE.var())
            .map_or(0, Value::raw)
    }

    /// Send the boot-up message; fault times count from `now`.
    pub fn boot<F: Frame>(&mut self, now: Duration) -> Vec<F> {
        self.started = Some(now);
        self.jumps_applied_until_s = f64::NEG_INFINITY;
        self.slave.boot(now).frames
    }

    /// Take a new true state of this encoder's coordinate.
    pub fn on_truth(&mut self, truth: CoordinateTruth) {
        let finite = [truth.position, truth.velocity, truth.acceleration]
            .iter()
            .all(|x| x.is_finite());
        if !finite {
            return;
        }
        self.counter.power_on(truth.position);
        self.truth = Some(truth);
    }

    /// Process a control-bus frame received at `now`.
    pub fn handle_frame<F: Frame>(&mut self, now: Duration, frame: &F) -> SlaveOutput<F> {
        if self.is_sdo_request(frame) {
            // A read of 0x6004 over SDO gets the present position.
            self.sample(now.saturating_sub(self.latency));
        }
        let out = self.slave.handle_frame(now, frame);
        self.react(now, out)
    }

    fn is_sdo_request<F: Frame>(&self, frame: &F) -> bool {
        protocol::frame::frame_cob_id(frame)
            .is_ok_and(|cob| cob == CobId::sdo_rx(self.slave.node()))
    }

    /// Run the timers (heartbeat, cyclic timer).
    pub fn poll<F: Frame>(&mut self, now: Duration) -> SlaveOutput<F> {
        if self.started.is_none() {
            self.started = Some(now);
        }
        let out = self.slave.poll(now);
        self.react(now, out)
    }

    /// True if TPDO1 goes on its own event timer (a poll samples), not on SYNC.
    pub fn sends_on_timer(&self) -> bool {
        let od = self.slave.od();
        let on_timer = matches!(od.get(TPDO1_TRANSMISSION_TYPE), Some(Value::U8(t)) if t >= transmission::EVENT_MANUFACTURER);
        on_timer && matches!(od.get(TPDO1_EVENT_TIMER), Some(Value::U16(ms)) if ms > 0)
    }

    /// Return when [`EncoderNode::poll`] must next run.
    pub fn next_deadline(&self) -> Option<Duration> {
        self.slave.next_deadline()
    }

    fn react<F: Frame>(&mut self, now: Duration, mut out: SlaveOutput<F>) -> SlaveOutput<F> {
        let events = std::mem::take(&mut out.events);
        for event in &events {
            match event {
                Event::TpdoDue(n) => {
                    let sampled_at = now.saturating_sub(self.latency);
                    self.sample(sampled_at);
                    if self.faults.silent(self.since_start_s(now)) {
                        self.stats.tpdos_suppressed += 1;
                    } else if let Ok(frame) = self.slave.tpdo_frame(*n) {
                        self.stats.tpdos_sent += 1;
                        out.frames.push(frame);
                    }
                }
                Event::Written(addr) => self.on_written(now, *addr),
                Event::Reset(scope) => self.on_reset(now, *scope),
                _ => {}
            }
        }
        out.events = events;
        out
    }

    fn on_written(&mut self, now: Duration, addr: ObjectAddr) {
        let od = self.slave.od();
        if addr == PRESET_VALUE.var() {
            let preset = od.get(addr).map_or(0, Value::raw);
            let raw = self.noiseless_raw(now);
            self.counter.preset(raw, preset);
            self.frozen = None;
            self.sample(now);
        } else if addr == OPERATING_PARAMETERS.var() {
            let params = OperatingParameters(od.get(addr).map_or(0, |v| v.raw() as u16));
            self.counter.set_reversed(params.reversed());
        } else if addr == TOTAL_MEASURING_RANGE.var() {
            let range = od.get(addr).map_or(0, Value::raw);
            if let Scale::Rotary { counts_per_rev, .. } = self.counter.scale() {
                self.counter.set_scale(Scale::Rotary {
                    counts_per_rev,
                    total_range: range,
                });
                let preset = od.get(PRESET_VALUE.var()).unwrap_or(Value::U32(0));
                let od = self.slave.od_mut();
                od.insert(PRESET_VALUE.var(), preset_entry(range));
                let _ = od.set(PRESET_VALUE.var(), preset);
                self.sample(now);
            }
        } else if addr == CYCLIC_TIMER.var() {
            self.apply_cyclic_timer(now);
        } else if addr == TPDO1_EVENT_TIMER {
            // Keep 0x6200 the mirror of TPDO1's event timer.
            let ms = od.get(addr).map_or(0, |v| v.raw() as u16);
            let _ = self.slave.od_mut().set(CYCLIC_TIMER.var(), Value::U16(ms));
        }
    }

    /// CiA 406: a cyclic timer above 0 sends TPDO1 on its own period instead of on SYNC.
    fn apply_cyclic_timer(&mut self, now: Duration) {
        let ms = match self.slave.od().get(CYCLIC_TIMER.var()) {
            Some(Value::U16(ms)) => ms,
            _ => 0,
        };
        let current = match self.slave.od().get(TPDO1_TRANSMISSION_TYPE) {
            Some(Value::U8(t)) => t,
            _ => 1,
        };
        let transmission_type = match (ms > 0, current >= transmission::EVENT_MANUFACTURER) {
            (true, true) => current,
            (true, false) => transmission::EVENT_PROFILE,
            (false, true) => 1,
            (false, false) => current,
        };
        let od = self.slave.od_mut();
        let _ = od.set(TPDO1_TRANSMISSION_TYPE, Value::U8(transmission_type));
        let _ = od.set(TPDO1_EVENT_TIMER, Value::U16(ms));
        self.slave.reconfigure(now);
    }

    fn on_reset(&mut self, now: Duration, scope: Reset) {
        if scope == Reset::Application {
            // An incremental encoder counts from zero again after a reset of its application.
            let here = self.truth.map(|t| t.at(now));
            self.counter.restart(here);
            self.counter.set_reversed(false);
            self.frozen = None;
            self.sample(now);
        }
        // 0x6200 survives a communication reset; TPDO1 follows it again.
        self.apply_cyclic_timer(now);
    }

    fn since_start_s(&self, t: Duration) -> f64 {
        let start = self.started.unwrap_or_default();
        if t >= start {
            (t - start).as_secs_f64()
        } else {
            -(start - t).as_secs_f64()
        }
    }

    fn noiseless_raw(&self, t: Duration) -> i64 {
        match self.truth {
            Some(truth) => self.counter.raw_counts(truth.at(t), 0.0),
            None => 0,
        }
    }

    /// Sample the position at `t` into 0x6004, with noise and the scripted faults.
    fn sample(&mut self, t: Duration) {
        let t_s = self.since_start_s(t);
        let jump = self.faults.jumps_between(self.jumps_applied_until_s, t_s);
        if jump != 0 {
            self.counter.jump(jump);
        }
        self.jumps_applied_until_s = self.jumps_applied_until_s.max(t_s);
        if self.faults.stuck(t_s) {
            if self.frozen.is_none() {
                self.frozen = Some(self.position_value());
            }
            return;
        }
        self.frozen = None;
        let noise = match self.noise {
            Some(normal) => normal.sample(&mut self.rng),
            None => 0.0,
        };
        let raw = match self.truth {
            Some(truth) => self.counter.raw_counts(truth.at(t), noise),
            None => {
                self.stats.samples_without_truth += 1;
                0
            }
        };
        let bits = self.counter.position_value(raw);
        let value = if self.counter.scale().is_rotary() {
            Value::U32(bits)
        } else {
            Value::I32(bits as i32)
        };
        let _ = self.slave.od_mut().set(POSITION_VALUE.var(), value);
    }

    /// Return the NMT state.
    pub fn state(&self) -> NmtState {
        self.slave.state()
    }
}
