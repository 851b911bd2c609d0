//! The slave node: NMT state machine, SDO server, heartbeats, PDO scheduling, EMCY.

use std::cell::{Cell, RefCell};
use std::time::Duration;

use embedded_can::Frame;
use protocol::emcy::{EmcyRepr, ErrorCode};
use protocol::frame::frame_cob_id;
use protocol::heartbeat::{HeartbeatRepr, NmtState, Reset};
use protocol::id::{CobId, FunctionCode, NodeId};
use protocol::nmt::{NmtCommand, NmtRepr};
use protocol::od::{
    COB_ID_EMCY, COB_ID_SYNC, CONSUMER_HEARTBEAT_TIME, ERROR_REGISTER, ObjectAddr,
    PRODUCER_HEARTBEAT_TIME,
};
use protocol::sdo::{self as wire, AbortCode, ClientCommand, ServerCommand};
use protocol::sync::SyncRepr;
use smallvec::SmallVec;

use crate::heartbeat::{Consumer, ConsumerEvent, Producer, check_consumer_entry};
use crate::od::{ObjectDictionary, OdError, Value};
use crate::pdo::{self, Direction, PdoParams};
use crate::sdo::{self, WriteCheck};
use protocol::pdo::PdoMapping;

/// Something the device application must know about.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Event {
    /// The NMT state changed.
    StateChanged {
        /// The state before.
        from: NmtState,
        /// The state now.
        to: NmtState,
    },
    /// A reset command was executed: the dictionary is back at its power-on values in `0`'s
    /// scope and the boot-up message is in the output. The application resets itself for
    /// [`Reset::Application`].
    Reset(Reset),
    /// An SDO download wrote this object.
    Written(ObjectAddr),
    /// A SYNC was received (pre-operational or operational).
    Sync {
        /// Its counter, if it carries one.
        counter: Option<u8>,
    },
    /// Transmit PDO `n` is due: bring its mapped values up to date, then send
    /// [`Slave::tpdo_frame`].
    TpdoDue(u16),
    /// Receive PDO `n` was received and written into these objects.
    Rpdo {
        /// The PDO number.
        pdo: u16,
        /// The objects written, in mapping order.
        written: Written,
    },
    /// Receive PDO `n` was refused (too short, or a mapped value out of range); CiA 301 lets
    /// the device answer with EMCY 0x8210.
    RpdoRefused {
        /// The PDO number.
        pdo: u16,
        /// Why.
        error: OdError,
    },
    /// Receive PDO `n` missed its deadline (event timer of its communication parameter).
    RpdoTimeout(u16),
    /// The heartbeat of a consumed node missed its consumer time.
    HeartbeatLost(NodeId),
    /// The heartbeat of a lost node is back.
    HeartbeatRestored {
        /// The node.
        node: NodeId,
        /// Its state.
        state: NmtState,
    },
    /// A consumed node sent its boot-up message (it restarted).
    RemoteBoot(NodeId),
}

/// How [`Slave::handle_frame`] treated a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Disposition {
    /// The frame was for this slave and was processed.
    Consumed,
    /// The frame was for this slave but not processed in the present NMT state.
    IgnoredInState,
    /// The frame was for this slave but malformed (counted, never answered with a panic).
    Malformed,
    /// The frame is not for the slave core; the device may handle it.
    NotMine,
}

/// The events of one call: a few at most in the steady state, kept off the heap.
pub type Events = SmallVec<[Event; 4]>;

pub use crate::pdo::Written;

/// Frames to send and events for the application, from one call.
#[derive(Debug, Clone, PartialEq)]
pub struct SlaveOutput<F> {
    /// Frames to send, in order.
    pub frames: Vec<F>,
    /// Events, in order.
    pub events: Events,
    /// How the input frame was treated (`NotMine` for [`Slave::poll`]).
    pub disposition: Disposition,
}

impl<F> Default for SlaveOutput<F> {
    fn default() -> Self {
        SlaveOutput {
            frames: Vec::new(),
            events: Events::new(),
            disposition: Disposition::NotMine,
        }
    }
}

impl<F> SlaveOutput<F> {
    /// Append another output's frames and events (keeps this disposition).
    pub fn extend(&mut self, other: SlaveOutput<F>) {
        self.frames.extend(other.frames);
        self.events.extend(other.events);
    }

    fn with(disposition: Disposition) -> SlaveOutput<F> {
        SlaveOutput {
            disposition,
            ..SlaveOutput::default()
        }
    }
}

/// What the slave counted: frames it refused or could not serve.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SlaveCounters {
    /// Frames for this slave that failed to decode.
    pub malformed: u64,
    /// Frames for this slave not processed in the present NMT state.
    pub ignored_in_state: u64,
    /// NMT commands with an unknown command specifier.
    pub unknown_nmt: u64,
    /// SDO requests answered.
    pub sdo_requests: u64,
    /// SDO requests answered with an abort.
    pub sdo_aborts: u64,
    /// Receive PDOs refused.
    pub rpdo_refused: u64,
}

#[derive(Debug, Clone, PartialEq, Eq)]
struct TpdoSchedule {
    pdo: u16,
    syncs: u8,
    timer_ms: u16,
    next_due: Option<Duration>,
}

#[derive(Debug, Clone, PartialEq, Eq)]
struct RpdoMonitor {
    pdo: u16,
    last_received: Option<Duration>,
    timed_out: bool,
}

/// A CANopen slave over an object dictionary. Pure: time and frames are arguments.
///
/// The slave owns NMT (commands to this node or to all), the SDO server on the predefined
/// COB-IDs, the heartbeat producer (0x1017) and consumer (0x1016), the SYNC-driven and
/// timer-driven scheduling of the transmit PDOs, reception and deadline monitoring of the
/// receive PDOs, and the EMCY frame with the error register (0x1001). The application reacts
/// to the [`Event`]s and keeps its process values in the dictionary.
///
/// A node loop calls [`Slave::boot`] once, [`Slave::handle_frame`] for each received frame,
/// and [`Slave::poll`] no later than [`Slave::next_deadline`].
#[derive(Debug, Clone)]
pub struct Slave<D> {
    node: NodeId,
    od: D,
    state: NmtState,
    producer: Producer,
    consumer: Consumer,
    tpdos: Vec<TpdoSchedule>,
    rpdos: Vec<RpdoMonitor>,
    params: ParamCache,
    /// Some valid transmit PDO is of type 255 (sent on change, see [`Slave::changed_tpdos`]).
    on_change: bool,
    /// The payload each type-255 transmit PDO was last built with, by PDO number − 1.
    last_payloads: RefCell<[Option<pdo::Payload>; MAX_PDOS as usize]>,
    /// The SDO server and its transfer in progress.
    sdo: sdo::Server,
    counters: SlaveCounters,
    /// [`Slave::next_deadline`] as last computed; forgotten by every call that may move a timer.
    deadline: Cell<Option<Option<Duration>>>,
}

/// The communication parameters and mappings of PDOs 1..=[`MAX_PDOS`] in both directions, as
/// last read from the dictionary, and the dictionary's communication generation they were
/// read at: the node looks them up on every frame and timer, and they change only when the
/// master configures the node.
#[derive(Debug, Clone, Default)]
struct ParamCache {
    table: RefCell<Option<(u64, PdoTable)>>,
}

#[derive(Debug, Clone, Copy)]
struct PdoTable {
    transmit: [PdoEntry; MAX_PDOS as usize],
    receive: [PdoEntry; MAX_PDOS as usize],
}

#[derive(Debug, Clone, Copy)]
struct PdoEntry {
    params: Result<PdoParams, OdError>,
    mapping: Result<PdoMapping, OdError>,
}

impl ParamCache {
    /// The entry of PDO `n`, read again from `od` if its communication area changed.
    fn entry(&self, od: &impl ObjectDictionary, direction: Direction, n: u16) -> PdoEntry {
        let generation = od.communication_generation();
        let mut table = self.table.borrow_mut();
        let pdos = match &mut *table {
            Some((g, pdos)) if *g == generation => pdos,
            slot => {
                let read = |direction| {
                    std::array::from_fn(|i| {
                        let n = i as u16 + 1;
                        PdoEntry {
                            params: pdo::params(od, direction, n),
                            mapping: pdo::mapping(od, direction, n),
                        }
                    })
                };
                let pdos = PdoTable {
                    transmit: read(Direction::Transmit),
                    receive: read(Direction::Receive),
                };
                &mut slot.insert((generation, pdos)).1
            }
        };
        let all = match direction {
            Direction::Transmit => &pdos.transmit,
            Direction::Receive => &pdos.receive,
        };
        usize::from(n)
            .checked_sub(1)
            .and_then(|i| all.get(i).copied())
            .unwrap_or(PdoEntry {
                params: Err(OdError::NoObject),
                mapping: Err(OdError::NoObject),
            })
    }

    fn get(
        &self,
        od: &impl ObjectDictionary,
        direction: Direction,
        n: u16,
    ) -> Result<PdoParams, OdError> {
        self.entry(od, direction, n).params
    }

    fn mapping(
        &self,
        od: &impl ObjectDictionary,
        direction: Direction,
        n: u16,
    ) -> Result<PdoMapping, OdError> {
        self.entry(od, direction, n).mapping
    }
}

/// The PDO numbers a slave looks for in its dictionary.
const MAX_PDOS: u16 = 8;

impl<D: ObjectDictionary> Slave<D> {
    /// A slave in the Initialising state; [`Slave::boot`] sends the boot-up message.
    ///
    /// The PDOs are those whose communication parameters (PDO 1..=8) are in `od` now.
    pub fn new(node: NodeId, od: D) -> Slave<D> {
        let present = |direction| {
            (1..=MAX_PDOS)
                .filter(|&n| pdo::params(&od, direction, n).is_ok())
                .collect::<Vec<_>>()
        };
        let tpdos = present(Direction::Transmit)
            .into_iter()
            .map(|pdo| TpdoSchedule {
                pdo,
                syncs: 0,
                timer_ms: 0,
                next_due: None,
            })
            .collect();
        let rpdos = present(Direction::Receive)
            .into_iter()
            .map(|pdo| RpdoMonitor {
                pdo,
                last_received: None,
                timed_out: false,
            })
            .collect();
        Slave {
            node,
            od,
            state: NmtState::BootUp,
            producer: Producer::default(),
            consumer: Consumer::default(),
            tpdos,
            rpdos,
            params: ParamCache::default(),
            on_change: false,
            last_payloads: RefCell::new(Default::default()),
            sdo: sdo::Server::default(),
            counters: SlaveCounters::default(),
            deadline: Cell::new(None),
        }
    }

    /// Produce the heartbeats on the grid `phase + j·period` of the node's clock
    /// ([`protocol::heartbeat::next_on_grid`]) instead of one period after each start.
    pub fn with_heartbeat_phase(mut self, phase: Option<Duration>) -> Slave<D> {
        self.producer.set_phase(Duration::ZERO, phase);
        self
    }

    /// Return the node ID.
    pub fn node(&self) -> NodeId {
        self.node
    }

    /// Return the NMT state ([`NmtState::BootUp`] before [`Slave::boot`]).
    pub fn state(&self) -> NmtState {
        self.state
    }

    /// Return the dictionary.
    pub fn od(&self) -> &D {
        &self.od
    }

    /// Return the dictionary for the application's updates. Call [`Slave::reconfigure`] after
    /// changing communication parameters (0x1016, 0x1017, PDO parameters) this way.
    pub fn od_mut(&mut self) -> &mut D {
        self.deadline.set(None);
        &mut self.od
    }

    /// Return the counters.
    pub fn counters(&self) -> SlaveCounters {
        self.counters
    }

    /// Return the heartbeat consumer (state of the monitored nodes).
    pub fn consumer(&self) -> &Consumer {
        &self.consumer
    }

    /// Send the boot-up message and enter pre-operational.
    pub fn boot<F: Frame>(&mut self, now: Duration) -> SlaveOutput<F> {
        self.deadline.set(None);
        let mut out = SlaveOutput::default();
        let from = self.state;
        self.boot_into(now, from, &mut out);
        out
    }

    fn boot_into<F: Frame>(&mut self, now: Duration, from: NmtState, out: &mut SlaveOutput<F>) {
        out.frames.push(
            HeartbeatRepr {
                node: self.node,
                state: NmtState::BootUp,
            }
            .to_frame(),
        );
        self.producer.configure(now, self.producer_period_ms());
        self.consumer.restart();
        self.reconfigure(now);
        self.set_state(now, NmtState::PreOperational, from, out);
    }

    fn producer_period_ms(&self) -> u16 {
        match self.od.read(PRODUCER_HEARTBEAT_TIME.var()) {
            Ok(Value::U16(ms)) => ms,
            _ => 0,
        }
    }

    /// Re-read the heartbeat and PDO parameters from the dictionary.
    pub fn reconfigure(&mut self, now: Duration) {
        self.deadline.set(None);
        let period = self.producer_period_ms();
        let wanted = (period > 0).then(|| Duration::from_millis(u64::from(period)));
        if self.producer.period() != wanted {
            self.producer.configure(now, period);
        }
        let entries = self.consumer_entries();
        self.consumer.configure(entries);
        self.refresh_tpdo_timers(now);
    }

    fn consumer_entries(&self) -> Vec<u32> {
        let count = match self.od.read(CONSUMER_HEARTBEAT_TIME.sub(0)) {
            Ok(Value::U8(n)) => n,
            _ => 0,
        };
        (1..=count)
            .filter_map(|sub| self.od.read(CONSUMER_HEARTBEAT_TIME.sub(sub)).ok())
            .map(Value::raw)
            .collect()
    }

    fn set_state<F>(
        &mut self,
        now: Duration,
        to: NmtState,
        from: NmtState,
        out: &mut SlaveOutput<F>,
    ) {
        self.state = to;
        if from != to {
            if to == NmtState::Operational {
                for t in &mut self.tpdos {
                    t.syncs = 0;
                    t.timer_ms = 0;
                    t.next_due = None;
                }
                // Entering operational is a change for every PDO sent on change.
                *self.last_payloads.get_mut() = Default::default();
                self.refresh_tpdo_timers(now);
            }
            if from == NmtState::Operational {
                for r in &mut self.rpdos {
                    r.last_received = None;
                    r.timed_out = false;
                }
            }
            out.events.push(Event::StateChanged { from, to });
        }
    }

    /// Process one received frame.
    pub fn handle_frame<F: Frame>(&mut self, now: Duration, frame: &F) -> SlaveOutput<F> {
        self.deadline.set(None);
        let Ok(cob) = frame_cob_id(frame) else {
            return SlaveOutput::default();
        };
        if cob == CobId::NMT {
            return self.handle_nmt(now, frame);
        }
        if cob == self.sync_cob_id() {
            return self.handle_sync(frame);
        }
        if cob == CobId::sdo_rx(self.node) {
            return self.handle_sdo(now, frame);
        }
        if let (FunctionCode::Heartbeat, Some(node)) = cob.function() {
            if self.consumer.monitors(node) {
                return self.handle_heartbeat(now, frame);
            }
            return SlaveOutput::default();
        }
        if let Some(pdo) = self.rpdo_for(cob) {
            return self.handle_rpdo(now, pdo, frame);
        }
        SlaveOutput::default()
    }

    fn malformed<F>(&mut self) -> SlaveOutput<F> {
        self.counters.malformed += 1;
        SlaveOutput::with(Disposition::Malformed)
    }

    fn ignored<F>(&mut self) -> SlaveOutput<F> {
        self.counters.ignored_in_state += 1;
        SlaveOutput::with(Disposition::IgnoredInState)
    }

    fn handle_nmt<F: Frame>(&mut self, now: Duration, frame: &F) -> SlaveOutput<F> {
        let Ok(nmt) = NmtRepr::from_frame(frame) else {
            return self.malformed();
        };
        if nmt.target.is_some_and(|node| node != self.node) {
            return SlaveOutput::default();
        }
        let mut out = SlaveOutput::with(Disposition::Consumed);
        if let NmtCommand::Unknown(_) = nmt.command {
            self.counters.unknown_nmt += 1;
            return out;
        }
        let from = self.state;
        let transition = from.on_command(nmt.command);
        match transition.reset {
            Some(scope) => {
                self.sdo.cancel();
                self.od.reset(scope);
                for r in &mut self.rpdos {
                    r.last_received = None;
                    r.timed_out = false;
                }
                out.events.push(Event::Reset(scope));
                self.state = NmtState::BootUp;
                self.boot_into(now, from, &mut out);
            }
            None => self.set_state(now, transition.state, from, &mut out),
        }
        out
    }

    fn sync_cob_id(&self) -> CobId {
        match self.od.read(COB_ID_SYNC.var()) {
            Ok(Value::U32(raw)) => CobId::new((raw & 0x7FF) as u16).unwrap_or(CobId::SYNC),
            _ => CobId::SYNC,
        }
    }

    fn handle_sync<F: Frame>(&mut self, frame: &F) -> SlaveOutput<F> {
        let Ok(sync) = SyncRepr::from_frame_on(frame, self.sync_cob_id()) else {
            return self.malformed();
        };
        if !self.state.sdo_allowed() {
            return self.ignored();
        }
        let mut out = SlaveOutput::with(Disposition::Consumed);
        out.events.push(Event::Sync {
            counter: sync.counter,
        });
        if self.state.pdo_allowed() {
            for t in &mut self.tpdos {
                let Ok(params) = self.params.get(&self.od, Direction::Transmit, t.pdo) else {
                    continue;
                };
                if !params.valid || !params.is_synchronous() {
                    continue;
                }
                // Type 0 (synchronous, acyclic) is sent on every SYNC: the process values of
                // the rig's devices change all the time, so an "event" is always pending.
                let every = params.transmission_type.max(1);
                t.syncs = t.syncs.saturating_add(1);
                if t.syncs >= every {
                    t.syncs = 0;
                    out.events.push(Event::TpdoDue(t.pdo));
                }
            }
        }
        out
    }

    fn handle_sdo<F: Frame>(&mut self, now: Duration, frame: &F) -> SlaveOutput<F> {
        if !self.state.sdo_allowed() {
            return self.ignored();
        }
        if frame.is_remote_frame() {
            return self.malformed();
        }
        let data = frame.data();
        let mut out = SlaveOutput::with(Disposition::Consumed);
        let command = match ClientCommand::from_bytes(data) {
            Ok(command) => command,
            Err(_) => {
                self.counters.malformed += 1;
                // An 8-byte request with reserved bits set still names its object: abort it so
                // the client does not wait for its timeout.
                let Ok(packet) = wire::Packet::new_checked(data) else {
                    out.disposition = Disposition::Malformed;
                    return out;
                };
                out.disposition = Disposition::Malformed;
                self.respond(
                    ServerCommand::Abort {
                        addr: packet.addr(),
                        code: AbortCode::UNKNOWN_COMMAND,
                    },
                    &mut out,
                );
                return out;
            }
        };
        let served = self
            .sdo
            .serve(&mut self.od, self.state, now, command, &ConsumerCheck);
        if let Some(response) = served.response {
            self.respond(response, &mut out);
        }
        if let Some(addr) = served.written {
            self.after_write(now, addr);
            out.events.push(Event::Written(addr));
        }
        out
    }

    fn respond<F: Frame>(&mut self, response: ServerCommand, out: &mut SlaveOutput<F>) {
        self.counters.sdo_requests += 1;
        if matches!(response, ServerCommand::Abort { .. }) {
            self.counters.sdo_aborts += 1;
        }
        out.frames.push(response.to_frame(self.node));
    }

    fn after_write(&mut self, now: Duration, addr: ObjectAddr) {
        if addr.index == PRODUCER_HEARTBEAT_TIME {
            self.producer.configure(now, self.producer_period_ms());
        } else if addr.index == CONSUMER_HEARTBEAT_TIME {
            let entries = self.consumer_entries();
            self.consumer.configure(entries);
        } else if (0x1800..=0x19FF).contains(&addr.index.0) {
            self.refresh_tpdo_timers(now);
        }
    }

    fn handle_heartbeat<F: Frame>(&mut self, now: Duration, frame: &F) -> SlaveOutput<F> {
        let Ok(heartbeat) = HeartbeatRepr::from_frame(frame) else {
            return self.malformed();
        };
        let mut out = SlaveOutput::with(Disposition::Consumed);
        match self
            .consumer
            .on_heartbeat(now, heartbeat.node, heartbeat.state)
        {
            Some(ConsumerEvent::BootUp(node)) => out.events.push(Event::RemoteBoot(node)),
            Some(ConsumerEvent::Restored(node, state)) => {
                out.events.push(Event::HeartbeatRestored { node, state });
            }
            Some(ConsumerEvent::Lost(node)) => out.events.push(Event::HeartbeatLost(node)),
            None => {}
        }
        out
    }

    fn rpdo_for(&self, cob: CobId) -> Option<u16> {
        self.rpdos.iter().map(|r| r.pdo).find(|&n| {
            self.params
                .get(&self.od, Direction::Receive, n)
                .is_ok_and(|p| p.valid && p.cob_id == cob)
        })
    }

    fn handle_rpdo<F: Frame>(&mut self, now: Duration, n: u16, frame: &F) -> SlaveOutput<F> {
        if !self.state.pdo_allowed() {
            return self.ignored();
        }
        if frame.is_remote_frame() {
            return self.malformed();
        }
        let result = self
            .params
            .mapping(&self.od, Direction::Receive, n)
            .and_then(|mapping| pdo::unpack(&mut self.od, &mapping, frame.data()));
        let mut out = SlaveOutput::with(Disposition::Consumed);
        match result {
            Ok(written) => {
                if let Some(r) = self.rpdos.iter_mut().find(|r| r.pdo == n) {
                    r.last_received = Some(now);
                    r.timed_out = false;
                }
                out.events.push(Event::Rpdo { pdo: n, written });
            }
            Err(error) => {
                self.counters.rpdo_refused += 1;
                out.disposition = Disposition::Malformed;
                out.events.push(Event::RpdoRefused { pdo: n, error });
            }
        }
        out
    }

    fn refresh_tpdo_timers(&mut self, now: Duration) {
        self.on_change = self.tpdos.iter().any(|t| {
            self.params
                .get(&self.od, Direction::Transmit, t.pdo)
                .is_ok_and(|p| p.valid && p.transmission_type == pdo::transmission::EVENT_PROFILE)
        });
        for t in &mut self.tpdos {
            let timer_ms = self
                .params
                .get(&self.od, Direction::Transmit, t.pdo)
                .ok()
                .filter(|p| p.valid && p.is_event_driven())
                .map_or(0, |p| p.event_timer_ms);
            if timer_ms != t.timer_ms {
                t.timer_ms = timer_ms;
                t.next_due =
                    (timer_ms > 0).then(|| now + Duration::from_millis(u64::from(timer_ms)));
            }
        }
    }

    fn rpdo_deadline(&self, r: &RpdoMonitor) -> Option<Duration> {
        if r.timed_out {
            return None;
        }
        let last = r.last_received?;
        let timeout = self
            .params
            .get(&self.od, Direction::Receive, r.pdo)
            .ok()
            .map(|p| p.event_timer_ms)
            .filter(|&ms| ms > 0)?;
        Some(last + Duration::from_millis(u64::from(timeout)))
    }

    /// Run the timers: heartbeat producer and consumer, TPDO event timers, RPDO deadlines.
    /// Before [`Slave::boot`] this boots the node.
    pub fn poll<F: Frame>(&mut self, now: Duration) -> SlaveOutput<F> {
        self.deadline.set(None);
        let mut out = SlaveOutput::default();
        if self.state == NmtState::BootUp {
            self.boot_into(now, NmtState::BootUp, &mut out);
        }
        if self.producer.poll(now) {
            out.frames.push(
                HeartbeatRepr {
                    node: self.node,
                    state: self.state,
                }
                .to_frame(),
            );
        }
        if let Some(abort) = self.sdo.poll(now) {
            // No SDO traffic in stopped: the transfer just ends there.
            if self.state.sdo_allowed() {
                self.respond(abort, &mut out);
            }
        }
        for event in self.consumer.poll(now) {
            if let ConsumerEvent::Lost(node) = event {
                out.events.push(Event::HeartbeatLost(node));
            }
        }
        if self.state.pdo_allowed() {
            self.refresh_tpdo_timers(now);
            for t in &mut self.tpdos {
                let Some(due) = t.next_due else { continue };
                if now >= due {
                    let period = Duration::from_millis(u64::from(t.timer_ms));
                    let next = due + period;
                    t.next_due = Some(if next > now { next } else { now + period });
                    out.events.push(Event::TpdoDue(t.pdo));
                }
            }
            let expired: Vec<u16> = self
                .rpdos
                .iter()
                .filter(|r| self.rpdo_deadline(r).is_some_and(|d| now > d))
                .map(|r| r.pdo)
                .collect();
            for n in expired {
                if let Some(r) = self.rpdos.iter_mut().find(|r| r.pdo == n) {
                    r.timed_out = true;
                }
                out.events.push(Event::RpdoTimeout(n));
            }
        }
        out
    }

    /// Return when [`Slave::poll`] must next run, `None` if no timer is armed.
    pub fn next_deadline(&self) -> Option<Duration> {
        // Called before every wait of a node loop, and kept until a call moves a timer.
        if let Some(deadline) = self.deadline.get() {
            return deadline;
        }
        let deadline = self.compute_next_deadline();
        self.deadline.set(Some(deadline));
        deadline
    }

    fn compute_next_deadline(&self) -> Option<Duration> {
        // No allocation.
        let pdo = self.state.pdo_allowed();
        let tpdos = self.tpdos.iter().filter(|_| pdo).map(|t| t.next_due);
        let rpdos = self
            .rpdos
            .iter()
            .filter(|_| pdo)
            .map(|r| self.rpdo_deadline(r));
        [
            self.producer.next_due(),
            self.consumer.next_deadline(),
            self.sdo.deadline(),
        ]
        .into_iter()
        .chain(tpdos)
        .chain(rpdos)
        .flatten()
        .min()
    }

    /// Build transmit PDO `n` from the current dictionary values.
    ///
    /// # Errors
    /// [`OdError::NoObject`] if the PDO does not exist, [`OdError::DeviceState`] if it is
    /// switched off (COB-ID bit 31) or the node is not operational, or a mapping error.
    pub fn tpdo_frame<F: Frame>(&self, n: u16) -> Result<F, OdError> {
        let params = self.params.get(&self.od, Direction::Transmit, n)?;
        if !params.valid || !self.state.pdo_allowed() {
            return Err(OdError::DeviceState);
        }
        let mapping = self.params.mapping(&self.od, Direction::Transmit, n)?;
        let data = pdo::pack(&self.od, &mapping)?;
        let frame = protocol::frame::fd(params.cob_id, &data).ok_or(OdError::PdoTooLong)?;
        if params.transmission_type == pdo::transmission::EVENT_PROFILE {
            let mut payloads = self.last_payloads.borrow_mut();
            if let Some(last) = usize::from(n)
                .checked_sub(1)
                .and_then(|i| payloads.get_mut(i))
            {
                *last = Some(data);
            }
        }
        Ok(frame)
    }

    /// Build the transmit PDOs of type 255 whose mapped values changed since each was last
    /// built (or since the node entered operational): CiA 301's event-driven transmission,
    /// the event being a change of the mapped values (e.g. the statusword of a CiA 402 drive).
    /// Type 254 is sent by its event timer only. The application calls this after updating
    /// its process values; without a type-255 PDO it costs nothing.
    pub fn changed_tpdos<F: Frame>(&self) -> Vec<F> {
        if !self.on_change || !self.state.pdo_allowed() {
            return Vec::new();
        }
        let mut frames = Vec::new();
        for t in &self.tpdos {
            let Ok(params) = self.params.get(&self.od, Direction::Transmit, t.pdo) else {
                continue;
            };
            if !params.valid || params.transmission_type != pdo::transmission::EVENT_PROFILE {
                continue;
            }
            let Ok(data) = self
                .params
                .mapping(&self.od, Direction::Transmit, t.pdo)
                .and_then(|mapping| pdo::pack(&self.od, &mapping))
            else {
                continue;
            };
            let i = usize::from(t.pdo) - 1;
            if self
                .last_payloads
                .borrow()
                .get(i)
                .is_some_and(|last| last.as_ref() == Some(&data))
            {
                continue;
            }
            if let Ok(frame) = self.tpdo_frame(t.pdo) {
                frames.push(frame);
            }
        }
        frames
    }

    /// Build an EMCY frame for `code` and record it in the error register (0x1001).
    ///
    /// The register gets the code's bits ([`ErrorCode::register_bits`]) added; the code
    /// [`ErrorCode::NO_ERROR`] clears it ("error reset"). `None` in stopped or before boot,
    /// where CiA 301 forbids EMCY.
    pub fn emcy<F: Frame>(&mut self, code: ErrorCode, vendor: [u8; 5]) -> Option<F> {
        if !self.state.sdo_allowed() {
            return None;
        }
        let register = if code == ErrorCode::NO_ERROR {
            0
        } else {
            let current = match self.od.read(ERROR_REGISTER.var()) {
                Ok(Value::U8(r)) => r,
                _ => 0,
            };
            current | code.register_bits()
        };
        // A device without 0x1001 still sends the register in the frame.
        let _ = self.od.write(ERROR_REGISTER.var(), Value::U8(register));
        let cob = match self.od.read(COB_ID_EMCY.var()) {
            Ok(Value::U32(raw)) => {
                CobId::new((raw & 0x7FF) as u16).unwrap_or(CobId::emcy(self.node))
            }
            _ => CobId::emcy(self.node),
        };
        let repr = EmcyRepr {
            code,
            register,
            vendor,
        };
        Some(protocol::frame::classic(cob, &repr.to_bytes()))
    }
}

/// The heartbeat consumer's check on every write of a 0x1016 entry: at most one entry per
/// monitored node (CiA 301 aborts a second one with 0x0604_0043).
struct ConsumerCheck;

impl<D: ObjectDictionary> WriteCheck<D> for ConsumerCheck {
    fn check(&self, od: &D, addr: ObjectAddr, value: Value) -> Result<(), OdError> {
        if addr.index != CONSUMER_HEARTBEAT_TIME || addr.sub == 0 {
            return Ok(());
        }
        let others = (1..=u8::MAX)
            .filter(|&sub| sub != addr.sub)
            .map_while(|sub| od.read(CONSUMER_HEARTBEAT_TIME.sub(sub)).ok())
            .map(Value::raw);
        check_consumer_entry(value.raw(), others)
    }
}
