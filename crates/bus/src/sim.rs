//! An in-process CAN bus: many ports, bit timing, arbitration, fault injection, determinism.
//!
//! # Model
//!
//! * **Timing.** A frame occupies the bus for its exact-stuffing bit length
//!   ([`protocol::bits`], intermission included) at the configured bit rate(s). Receivers get it
//!   at its end of frame, i.e. three bit times (the intermission) before the bus is free again;
//!   its receive timestamp is that instant, `epoch + (t − creation)`.
//! * **Queues and arbitration.** Each port has a FIFO transmit queue, like a SocketCAN socket
//!   behind a `pfifo_fast` qdisc and a driver with one transmit slot: only the head of each queue
//!   contends, so a port with a high-priority frame behind a low-priority one waits (head-of-line
//!   blocking, as on Linux). When the bus becomes free, every head queued by then contends and the
//!   lowest arbitration field wins ([`Frame::arbitration_key`]); a tie between two ports sending
//!   the same identifier goes to the port created first.
//! * **Delivery.** A frame goes to every other attached port whose filters pass it — a sender does
//!   not receive its own frames (SocketCAN's default). Each port's receive queue is bounded
//!   ([`SimConfig::rx_capacity`]); a frame arriving at a full queue is dropped and counted as an
//!   overrun, so a lagging receiver never blocks the bus. The taps ([`SimBus::tap`]) see every
//!   frame on the wire, with the same overrun policy.
//! * **Ideal links.** With [`SimConfig::ideal`] or a bit rate of 0 a frame is delivered the moment
//!   it is sent, with no arbitration and no bus time (the plant link). There a sender may also
//!   stamp a frame with an instant it has already passed ([`Bus::send_at`]): a node that
//!   computes several past instants at once publishes each with its own time.
//! * **Faults** ([`SimFaults`]): a dropped frame vanishes before reaching the bus (the sender's
//!   `send` still succeeds); a corrupted frame occupies the bus but every receiver discards it, as
//!   a CAN controller does on a CRC error (no automatic retransmission is modelled); extra delay and
//!   jitter postpone delivery without occupying the bus longer; during a bus-off period nothing is
//!   transmitted, `send` fails with [`Error::BusOff`], queued frames are discarded, and every port
//!   receives [`Error::BusOff`] at its start and [`Error::Restarted`] at its end.
//! * **Randomness** comes from one `ChaCha8Rng` seeded from [`SimConfig::seed`], drawn in the
//!   order frames are sent and transmitted. On tokio's current-thread runtime with the paused clock
//!   (`#[tokio::test(start_paused = true)]`) the same seed gives the same run, bit for bit.
//!
//! # Virtual time
//!
//! Tokio's paused clock jumps in whole milliseconds — a sleep of 47 µs wakes 1 ms later — while a
//! 1 Mbit/s frame lasts 50..160 µs. So that node reactions are not rounded to milliseconds, the bus
//! keeps its own sub-millisecond timeline:
//!
//! * a single bus task decides transmissions. It works only when every other task is idle
//!   (`yield_now`, which the current-thread scheduler resumes once its run queue is empty), so
//!   all frames queued at one instant arbitrate together. Usually it need not wait that long: it
//!   re-queues itself behind the tasks that were ready when it was woken (by a send, by its own
//!   delivery, by its timer), and once they have run and every port's owner waits in `recv`
//!   again, it goes on (a runtime turn saved per frame). A frame sent at that instant by a task
//!   that a receiver woke by other means (a channel, say) may therefore miss the instant's
//!   arbitration: a node should receive and send on its own port, in its own task. The future a
//!   runtime blocks on is polled only between batches of tasks, so for a receiver there the bus
//!   falls back to `yield_now` (correct, but slower: run nodes as spawned tasks);
//! * with [`SimConfig::lookahead`] (1 ms, the tokio timer granularity) it transmits, at clock tick
//!   `t`, frames that start before `t + 1 ms` — no task can wake before the next tick, so nothing
//!   can still arrive to contend — and delivers them right away, stamped with their exact times;
//! * a port enqueues a frame at `max(now, timestamp of the last item it received)`: a node that
//!   answers a frame answers at the frame's time, not at the clock tick when it ran.
//!
//! For real-time pacing (`controller sim --realtime`) set `lookahead` to zero: frames are then
//! delivered when the clock reaches them.

use std::collections::VecDeque;
use std::future::{Future, poll_fn};
use std::pin::Pin;
use std::sync::{Arc, Mutex, MutexGuard};
use std::task::{Context, Poll as TaskPoll, Waker};
use std::time::Duration;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tokio::task::AbortHandle;
use tokio::time::{Instant, Sleep};

use crate::frame::nanos;
use crate::{Bus, Error, Filter, Frame, Received, Timestamp};

/// Configuration of a simulated bus.
#[derive(Debug, Clone, PartialEq)]
pub struct SimConfig {
    /// Bus name (the interface name a candump log of it shows), e.g. `vcan0`.
    pub name: String,
    /// Nominal bit rate in bit/s; 0 makes the bus ideal.
    pub bitrate: u32,
    /// Data-phase bit rate of CAN FD frames with bit-rate switching; 0 means the nominal rate.
    pub data_bitrate: u32,
    /// Deliver every frame instantly: no bus time, no arbitration (the plant link).
    pub ideal: bool,
    /// Accept CAN FD frames; a classic bus rejects them with [`Error::Unsupported`].
    pub fd: bool,
    /// Put every classic data frame on the wire as a CAN FD frame with bit-rate switching and
    /// the same payload, as nodes whose controllers run in FD mode (CANopen FD) send them;
    /// remote frames stay classic. Needs `fd`.
    pub fd_frames: bool,
    /// Seed of the fault-injection randomness.
    pub seed: u64,
    /// Receive timestamp of the bus's creation instant, as time since the UNIX epoch.
    pub epoch: Duration,
    /// Injected faults.
    pub faults: SimFaults,
    /// How far ahead of the clock the bus may transmit; see the module docs. 1 ms for tokio's
    /// paused clock, zero for real time.
    pub lookahead: Duration,
    /// Capacity of each port's receive queue, in frames.
    pub rx_capacity: usize,
    /// Capacity of each port's transmit queue, in frames (Linux's default `txqueuelen` for CAN
    /// is 10).
    pub tx_capacity: usize,
    /// Capacity of each tap, in frames.
    pub tap_capacity: usize,
}

impl Default for SimConfig {
    /// A classic 1 Mbit/s bus named `sim0` in virtual time, no faults, seed 0, epoch
    /// 1 700 000 000 s.
    fn default() -> Self {
        SimConfig {
            name: "sim0".to_owned(),
            bitrate: 1_000_000,
            data_bitrate: 0,
            ideal: false,
            fd: false,
            fd_frames: false,
            seed: 0,
            epoch: Duration::from_secs(1_700_000_000),
            faults: SimFaults::default(),
            lookahead: Duration::from_millis(1),
            rx_capacity: 1024,
            tx_capacity: 32,
            tap_capacity: 1 << 16,
        }
    }
}

impl SimConfig {
    /// A classic bus called `name` at `bitrate` bit/s, other settings default.
    pub fn classic(name: impl Into<String>, bitrate: u32) -> Self {
        SimConfig {
            name: name.into(),
            bitrate,
            ..SimConfig::default()
        }
    }

    /// An ideal CAN FD link called `name`: instant delivery, no bus time.
    pub fn ideal_fd(name: impl Into<String>) -> Self {
        SimConfig {
            name: name.into(),
            bitrate: 0,
            ideal: true,
            fd: true,
            ..SimConfig::default()
        }
    }

    fn is_ideal(&self) -> bool {
        self.ideal || self.bitrate == 0
    }
}

/// Faults injected into a simulated bus.
///
/// Probabilities outside 0..=1 act as the nearest bound (NaN as 0).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SimFaults {
    /// Probability that a sent frame vanishes before reaching the bus.
    pub drop_probability: f64,
    /// Probability that a frame is corrupted on the wire: it takes bus time, no one receives it.
    pub corrupt_probability: f64,
    /// Delay added to every delivery.
    pub extra_delay: Duration,
    /// Uniform random delay in `0..delay_jitter` added per delivery, per receiver (order at each
    /// receiver is kept).
    pub delay_jitter: Duration,
    /// A bus-off period: `(start, duration)`, with `start` measured from the bus's creation.
    pub bus_off: Option<(Duration, Duration)>,
}

/// Longest delay, bus-off offset or lookahead honoured; longer ones are cut to this, so no
/// configuration can overflow the clock arithmetic.
const LONGEST: Duration = Duration::from_secs(10 * 365 * 24 * 3600);

impl SimFaults {
    /// The same faults with every duration cut to ten years.
    fn bounded(self) -> SimFaults {
        SimFaults {
            extra_delay: self.extra_delay.min(LONGEST),
            delay_jitter: self.delay_jitter.min(LONGEST),
            bus_off: self
                .bus_off
                .map(|(start, duration)| (start.min(LONGEST), duration.min(LONGEST))),
            ..self
        }
    }
}

/// A bus-off period `(start, end)` on the bus's timeline.
fn bus_off_window(faults: &SimFaults) -> Option<(Nanos, Nanos)> {
    faults.bus_off.map(|(start, duration)| {
        let start = nanos(start);
        (start, start + nanos(duration))
    })
}

/// Per-port counters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct PortStats {
    /// Frames this port put on the bus (including corrupted ones).
    pub tx_frames: u64,
    /// Frames this port sent that were lost: dropped by fault injection or by bus-off.
    pub tx_dropped: u64,
    /// Frames this port sent that were corrupted on the wire.
    pub tx_corrupted: u64,
    /// `send` calls refused: transmit queue full, bus off, unsupported frame, bus closed.
    pub tx_rejected: u64,
    /// Frames delivered into this port's receive queue.
    pub rx_frames: u64,
    /// Frames this port's filters rejected.
    pub rx_filtered: u64,
    /// Frames lost because this port's receive queue was full.
    pub rx_overruns: u64,
}

/// Whole-bus counters.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SimStats {
    /// Virtual time since the bus was created.
    pub elapsed: Duration,
    /// Time frames occupied the bus, intermission included.
    pub busy: Duration,
    /// Frames that went on the wire (corrupted ones included).
    pub frames: u64,
    /// Frames corrupted on the wire.
    pub corrupted: u64,
    /// Frames dropped (fault injection or bus-off).
    pub dropped: u64,
    /// Frames some tap missed because it was full.
    pub tap_overruns: u64,
    /// Counters of every port, in creation order, with its name.
    pub ports: Vec<(String, PortStats)>,
}

impl SimStats {
    /// Bus load: busy time over elapsed time (0 before any time has passed).
    pub fn load(&self) -> f64 {
        if self.elapsed.is_zero() {
            0.0
        } else {
            self.busy.as_secs_f64() / self.elapsed.as_secs_f64()
        }
    }

    /// The counters of the port called `name` (the first one, if several share it).
    pub fn port(&self, name: &str) -> Option<&PortStats> {
        self.ports
            .iter()
            .find(|(port, _)| port == name)
            .map(|(_, stats)| stats)
    }
}

/// A frame as a tap saw it on the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TapRecord {
    /// End-of-frame time.
    pub timestamp: Timestamp,
    /// The frame.
    pub frame: Frame,
    /// Index of the sending port (creation order, as in [`SimStats::ports`]).
    pub sender: usize,
    /// Whether the frame was corrupted (no receiver accepted it).
    pub corrupted: bool,
}

/// Receiver of every frame a simulated bus transmits, for candump recording.
///
/// On a timed bus a waiting [`SimTap::recv`] is woken once the bus has settled the frames of
/// the present instant, not after each frame: the records come in bursts, at the same virtual
/// time, and [`SimTap::try_recv`] sees each one as soon as it is on the wire.
pub struct SimTap {
    inner: Arc<Inner>,
    index: usize,
}

impl std::fmt::Debug for SimTap {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimTap")
            .field("bus", &self.inner.name)
            .finish_non_exhaustive()
    }
}

impl SimTap {
    /// The next record; `None` once the bus is gone and every record was read.
    ///
    /// Cancel-safe.
    pub async fn recv(&mut self) -> Option<TapRecord> {
        poll_fn(|cx| {
            let mut state = self.inner.lock();
            let gone = state.closed || state.detached;
            let tap = &mut state.taps[self.index];
            if let Some(record) = tap.records.pop_front() {
                return TaskPoll::Ready(Some(record));
            }
            if gone {
                return TaskPoll::Ready(None);
            }
            if !tap.waker.as_ref().is_some_and(|w| w.will_wake(cx.waker())) {
                tap.waker = Some(cx.waker().clone());
            }
            TaskPoll::Pending
        })
        .await
    }

    /// The next record if one is waiting.
    pub fn try_recv(&mut self) -> Option<TapRecord> {
        self.inner.lock().taps[self.index].records.pop_front()
    }

    /// Every record waiting, oldest first, taken at once.
    pub fn take_all(&mut self) -> VecDeque<TapRecord> {
        std::mem::take(&mut self.inner.lock().taps[self.index].records)
    }

    /// Make room for `additional` more records than are waiting (a hint: the tap's capacity
    /// is [`SimConfig::tap_capacity`] whatever is reserved).
    pub fn reserve(&mut self, additional: usize) {
        self.inner.lock().taps[self.index]
            .records
            .reserve(additional);
    }
}

impl Drop for SimTap {
    fn drop(&mut self) {
        let mut state = self.inner.lock();
        let tap = &mut state.taps[self.index];
        tap.open = false;
        tap.records = VecDeque::new();
        tap.waker = None;
    }
}

/// The records waiting for one [`SimTap`].
#[derive(Debug, Default)]
struct TapQueue {
    records: VecDeque<TapRecord>,
    /// The task waiting in `recv`, if any.
    waker: Option<Waker>,
    /// The tap has not been dropped.
    open: bool,
}

#[derive(Debug, Clone, Copy)]
enum Event {
    Frame(Frame),
    BusOff,
    Restarted,
}

/// Virtual time on a bus's own timeline: nanoseconds since the bus was created.
type Nanos = u64;

#[derive(Debug, Clone, Copy)]
struct Item {
    at: Nanos,
    event: Event,
}

#[derive(Debug)]
struct Pending {
    frame: Frame,
    enqueued: Nanos,
}

#[derive(Debug)]
struct PortState {
    name: String,
    attached: bool,
    tx: VecDeque<Pending>,
    rx: VecDeque<Item>,
    /// Scheduled bus-off and restart notices, in time order.
    notices: VecDeque<Item>,
    filters: Option<Vec<Filter>>,
    /// Time of the latest item handed to this port's owner: its sends are caused no earlier.
    causal: Nanos,
    /// Time of the latest item queued for this port (keeps jittered deliveries in order).
    last_at: Nanos,
    /// Time of the latest frame this port sent (a backdated send never goes before it).
    last_sent: Nanos,
    stats: PortStats,
    /// The task waiting in `recv`, if any.
    waker: Option<Waker>,
}

impl PortState {
    fn wake(&mut self) {
        if let Some(waker) = self.waker.take() {
            waker.wake();
        }
    }

    fn next_time(&self) -> Option<Nanos> {
        match (self.rx.front(), self.notices.front()) {
            (Some(frame), Some(notice)) => Some(frame.at.min(notice.at)),
            (Some(item), None) | (None, Some(item)) => Some(item.at),
            (None, None) => None,
        }
    }

    fn pop_next(&mut self) -> Option<Item> {
        match (self.rx.front(), self.notices.front()) {
            (Some(frame), Some(notice)) if notice.at < frame.at => self.notices.pop_front(),
            (Some(_), _) => self.rx.pop_front(),
            (None, _) => self.notices.pop_front(),
        }
    }
}

/// What the bus task does next.
enum Wait {
    /// Let the receivers of a delivery react, then step again.
    Quiesce,
    /// Sleep until this instant (or a new frame).
    Until(Nanos),
    /// Nothing queued: wait for a frame.
    Idle,
    /// The bus was shut down.
    Closed,
}

struct State {
    ideal: bool,
    fd: bool,
    fd_frames: bool,
    bitrate: u32,
    data_bitrate: u32,
    lookahead: Nanos,
    rx_capacity: usize,
    tx_capacity: usize,
    tap_capacity: usize,
    /// The receive timestamp of `created`.
    epoch: Timestamp,
    created: Instant,
    faults: SimFaults,
    /// `faults.bus_off` on this bus's timeline.
    bus_off: Option<(Nanos, Nanos)>,
    /// The intermission at the nominal bit rate.
    intermission: Nanos,
    rng: ChaCha8Rng,
    ports: Vec<PortState>,
    taps: Vec<TapQueue>,
    /// The bus is free (intermission over) from this instant.
    free_at: Nanos,
    /// Latest time of an item delivered by the bus task; a later transmission waits until it is
    /// visible, so its receiver can answer first.
    last_delivery: Option<Nanos>,
    busy: Nanos,
    frames: u64,
    corrupted: u64,
    dropped: u64,
    tap_overruns: u64,
    /// Records were tapped since the readers were last woken.
    taps_waiting: bool,
    closed: bool,
    /// Every `SimBus` and `SimPort` is gone: the taps end once read.
    detached: bool,
    driver: Option<AbortHandle>,
    /// The bus task, while it waits.
    driver_waker: Option<Waker>,
    /// Something changed since the bus task last stepped.
    driver_dirty: bool,
    /// The latest clock reading taken under the lock (the clock never reads earlier).
    clock_floor: Nanos,
}

impl State {
    fn wake_driver(&mut self) {
        self.driver_dirty = true;
        if let Some(waker) = self.driver_waker.take() {
            waker.wake();
        }
    }

    fn timestamp(&self, at: Nanos) -> Timestamp {
        Timestamp::from_nanos(self.epoch.as_nanos().saturating_add(at))
    }

    /// The time of a receive timestamp (the creation instant for one before it).
    fn time_of(&self, timestamp: Timestamp) -> Nanos {
        timestamp
            .as_nanos()
            .saturating_sub(self.epoch.as_nanos())
            .min(nanos(LONGEST))
    }

    /// The clock's reading on this bus's timeline.
    fn clock(&mut self) -> Nanos {
        let now = nanos(Instant::now().saturating_duration_since(self.created));
        self.clock_floor = self.clock_floor.max(now);
        self.clock_floor
    }

    /// The clock instant of a time on this bus's timeline.
    fn instant(&self, t: Nanos) -> Instant {
        self.created + Duration::from_nanos(t)
    }

    /// Whether an event at `t` may be acted on when the clock reads `now`.
    fn processable(&self, t: Nanos, now: Nanos) -> bool {
        t <= now || t < now + self.lookahead
    }

    /// The earliest clock reading at which an event at `t` becomes processable.
    fn wake_target(&self, t: Nanos) -> Nanos {
        match t.checked_sub(self.lookahead) {
            Some(early) if self.lookahead > 0 => early + 1,
            _ => t,
        }
    }

    fn in_bus_off(&self, t: Nanos) -> bool {
        self.bus_off
            .is_some_and(|(start, end)| start <= t && t < end)
    }

    fn draw(&mut self, probability: f64) -> bool {
        // `random::<f64>()` is in [0, 1): p ≤ 0 (or NaN) never fires, p ≥ 1 always does.
        probability > 0.0 && self.rng.random::<f64>() < probability
    }

    fn notices_from(&self, now: Nanos) -> Vec<Item> {
        match self.bus_off {
            Some((start, end)) if end > now => {
                let mut notices = Vec::with_capacity(2);
                if start >= now {
                    notices.push(Item {
                        at: start,
                        event: Event::BusOff,
                    });
                }
                notices.push(Item {
                    at: end,
                    event: Event::Restarted,
                });
                notices
            }
            _ => Vec::new(),
        }
    }

    fn tap(&mut self, record: TapRecord) {
        for tap in self.taps.iter_mut().filter(|tap| tap.open) {
            if tap.records.len() >= self.tap_capacity {
                self.tap_overruns += 1;
                continue;
            }
            tap.records.push_back(record);
        }
        if self.ideal {
            self.wake_taps();
        } else {
            // The bus task wakes the readers once it has settled this instant's frames: one
            // wake-up per burst instead of one per frame.
            self.taps_waiting = true;
        }
    }

    fn wake_taps(&mut self) {
        self.taps_waiting = false;
        for tap in &mut self.taps {
            if let Some(waker) = tap.waker.take() {
                waker.wake();
            }
        }
    }

    /// Hands `frame` from port `sender`, ending at `eof`, to every other port that accepts it.
    /// Returns whether anyone got it.
    fn deliver(&mut self, sender: usize, frame: &Frame, eof: Nanos) -> bool {
        let State {
            ports,
            rng,
            faults,
            rx_capacity,
            ..
        } = self;
        let mut delivered = false;
        for (index, port) in ports.iter_mut().enumerate() {
            if index == sender || !port.attached {
                continue;
            }
            if !Filter::list_matches(port.filters.as_deref(), frame) {
                port.stats.rx_filtered += 1;
                continue;
            }
            if port.rx.len() >= *rx_capacity {
                port.stats.rx_overruns += 1;
                continue;
            }
            let mut at = eof + nanos(faults.extra_delay);
            if !faults.delay_jitter.is_zero() {
                at += nanos(faults.delay_jitter.mul_f64(rng.random::<f64>()));
            }
            at = at.max(port.last_at);
            port.last_at = at;
            port.rx.push_back(Item {
                at,
                event: Event::Frame(*frame),
            });
            port.stats.rx_frames += 1;
            port.wake();
            delivered = true;
        }
        delivered
    }

    /// Puts a frame on the wire from `sender`, starting at `start`; returns whether anyone got it.
    fn transmit(&mut self, sender: usize, frame: Frame, start: Nanos) -> bool {
        let bits = frame.bits(protocol::bits::Stuffing::Exact);
        let on_bus = nanos(bits.duration(self.bitrate, self.data_bitrate_or_nominal()));
        let eof = start + on_bus.saturating_sub(self.intermission);
        self.free_at = start + on_bus;

        // A bus-off that begins while the frame is on the wire destroys it.
        if let Some((off_start, _)) = self.bus_off
            && start < off_start
            && off_start < eof
        {
            self.free_at = off_start;
            self.dropped += 1;
            self.ports[sender].stats.tx_dropped += 1;
            return false;
        }

        self.busy += on_bus;
        self.frames += 1;
        self.ports[sender].stats.tx_frames += 1;
        let corrupted = self.draw(self.faults.corrupt_probability);
        let record = TapRecord {
            timestamp: self.timestamp(eof),
            frame,
            sender,
            corrupted,
        };
        self.tap(record);
        if corrupted {
            self.corrupted += 1;
            self.ports[sender].stats.tx_corrupted += 1;
            return false;
        }
        self.deliver(sender, &frame, eof)
    }

    fn data_bitrate_or_nominal(&self) -> u32 {
        if self.data_bitrate == 0 {
            self.bitrate
        } else {
            self.data_bitrate
        }
    }

    /// The start of the next transmission and the winning port, from the queue heads.
    fn next_transmission(&self) -> Option<(Nanos, usize)> {
        let earliest = self
            .ports
            .iter()
            .filter_map(|port| port.tx.front().map(|pending| pending.enqueued))
            .min()?;
        let start = earliest.max(self.free_at);
        let winner = self
            .ports
            .iter()
            .enumerate()
            .filter_map(|(index, port)| {
                let head = port.tx.front()?;
                (head.enqueued <= start).then_some((head.frame.arbitration_key(), index))
            })
            .min()
            .map(|(_, index)| index)?;
        Some((start, winner))
    }

    /// Transmits everything that is settled at `now`; says what to wait for next.
    fn step(&mut self, now: Nanos) -> Wait {
        if self.closed {
            return Wait::Closed;
        }
        loop {
            let Some((start, winner)) = self.next_transmission() else {
                return Wait::Idle;
            };
            if let Some(last) = self.last_delivery
                && last <= start
                && !self.processable(last, now)
            {
                return Wait::Until(self.wake_target(last));
            }
            if !self.processable(start, now) {
                return Wait::Until(self.wake_target(start));
            }
            let Some(pending) = self.ports[winner].tx.pop_front() else {
                return Wait::Idle;
            };
            if self.in_bus_off(start) {
                self.dropped += 1;
                self.ports[winner].stats.tx_dropped += 1;
                continue;
            }
            if self.transmit(winner, pending.frame, start) {
                self.last_delivery = Some(self.ports_last_at());
                return Wait::Quiesce;
            }
        }
    }

    fn ports_last_at(&self) -> Nanos {
        self.ports
            .iter()
            .map(|port| port.last_at)
            .max()
            .unwrap_or(0)
    }

    fn stats(&mut self) -> SimStats {
        SimStats {
            elapsed: Duration::from_nanos(self.clock()),
            busy: Duration::from_nanos(self.busy),
            frames: self.frames,
            corrupted: self.corrupted,
            dropped: self.dropped,
            tap_overruns: self.tap_overruns,
            ports: self
                .ports
                .iter()
                .map(|port| (port.name.clone(), port.stats))
                .collect(),
        }
    }
}

struct Inner {
    name: String,
    state: Mutex<State>,
}

impl Inner {
    fn lock(&self) -> MutexGuard<'_, State> {
        // A panic elsewhere while holding the lock leaves counters and queues consistent
        // enough to go on; never turn it into a second panic.
        self.state
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }
}

/// Owner handle: when the last `SimBus`/`SimPort` goes, the bus task is stopped.
struct Handle {
    inner: Arc<Inner>,
}

impl Drop for Handle {
    fn drop(&mut self) {
        let mut state = self.inner.lock();
        if let Some(driver) = state.driver.take() {
            driver.abort();
        }
        state.detached = true;
        state.wake_taps();
    }
}

/// Waits, as the bus task, until something is sent or `timer` (if any) fires.
fn poll_driver_wait(
    inner: &Inner,
    timer: Option<&mut Pin<Box<Sleep>>>,
    cx: &mut Context<'_>,
) -> TaskPoll<()> {
    let mut state = inner.lock();
    if state.driver_dirty || state.closed {
        return TaskPoll::Ready(());
    }
    if !state
        .driver_waker
        .as_ref()
        .is_some_and(|waker| waker.will_wake(cx.waker()))
    {
        state.driver_waker = Some(cx.waker().clone());
    }
    drop(state);
    match timer {
        Some(timer) => timer.as_mut().poll(cx),
        None => TaskPoll::Pending,
    }
}

/// Whether every attached port's owner waits in `recv` on it again: every task this bus woke
/// has run, reacted and gone back to waiting.
fn receivers_waiting(inner: &Inner) -> bool {
    inner
        .lock()
        .ports
        .iter()
        .all(|port| !port.attached || port.waker.is_some())
}

/// Resumed once the tasks woken before this call have been polled: re-queued behind them, not
/// deferred until the whole runtime is idle as [`tokio::task::yield_now`] is.
async fn requeue() {
    let mut queued = false;
    poll_fn(|cx| {
        if queued {
            TaskPoll::Ready(())
        } else {
            queued = true;
            cx.waker().wake_by_ref();
            TaskPoll::Pending
        }
    })
    .await;
}

async fn drive(inner: Arc<Inner>) {
    let mut timer: Option<Pin<Box<Sleep>>> = None;
    loop {
        // Resumed once whatever may still be sent at this instant is queued: behind every task
        // that was ready when the bus task was woken (by a send, a delivery of its own, its
        // timer), it is enough that each port's owner waits in `recv` again — the common case,
        // and cheap: no runtime turn. When one of them is busy elsewhere, the scheduler must
        // have run every other ready task (`yield_now`, resumed once the run queue is empty).
        requeue().await;
        if !receivers_waiting(&inner) {
            tokio::task::yield_now().await;
        }
        let wait = {
            let mut state = inner.lock();
            state.driver_dirty = false;
            let now = state.clock();
            let wait = state.step(now);
            if state.taps_waiting && !matches!(wait, Wait::Quiesce) {
                state.wake_taps();
            }
            wait
        };
        match wait {
            Wait::Quiesce => {}
            Wait::Until(at) => {
                let at = inner.lock().instant(at);
                let timer = timer.get_or_insert_with(|| Box::pin(tokio::time::sleep_until(at)));
                if timer.deadline() != at {
                    timer.as_mut().reset(at);
                }
                poll_fn(|cx| poll_driver_wait(&inner, Some(&mut *timer), cx)).await;
            }
            Wait::Idle => poll_fn(|cx| poll_driver_wait(&inner, None, cx)).await,
            Wait::Closed => return,
        }
    }
}

/// A simulated CAN bus. Cheap to clone; every clone is the same bus.
///
/// Create it inside the tokio runtime whose clock should drive it (its creation instant is time
/// zero of its timestamps).
#[derive(Clone)]
pub struct SimBus {
    handle: Arc<Handle>,
}

impl std::fmt::Debug for SimBus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimBus")
            .field("name", &self.handle.inner.name)
            .finish_non_exhaustive()
    }
}

impl SimBus {
    /// A new bus with no ports.
    pub fn new(config: SimConfig) -> SimBus {
        let created = Instant::now();
        let faults = config.faults.bounded();
        let state = State {
            ideal: config.is_ideal(),
            fd: config.fd,
            fd_frames: config.fd && config.fd_frames,
            bitrate: config.bitrate,
            data_bitrate: config.data_bitrate,
            lookahead: nanos(config.lookahead.min(Duration::from_secs(1))),
            rx_capacity: config.rx_capacity.max(1),
            tx_capacity: config.tx_capacity.max(1),
            tap_capacity: config.tap_capacity.max(1),
            epoch: Timestamp::new(config.epoch),
            created,
            bus_off: bus_off_window(&faults),
            intermission: nanos(protocol::bits::bit_time(
                protocol::bits::INTERMISSION_BITS,
                config.bitrate,
            )),
            faults,
            rng: ChaCha8Rng::seed_from_u64(config.seed),
            ports: Vec::new(),
            taps: Vec::new(),
            free_at: 0,
            last_delivery: None,
            busy: 0,
            frames: 0,
            corrupted: 0,
            dropped: 0,
            tap_overruns: 0,
            taps_waiting: false,
            closed: false,
            detached: false,
            driver: None,
            driver_waker: None,
            driver_dirty: false,
            clock_floor: 0,
        };
        SimBus {
            handle: Arc::new(Handle {
                inner: Arc::new(Inner {
                    name: config.name,
                    state: Mutex::new(state),
                }),
            }),
        }
    }

    /// The bus name.
    pub fn name(&self) -> &str {
        &self.handle.inner.name
    }

    /// Attaches a new port called `name` (a node's socket). Its filters pass everything.
    pub fn port(&self, name: impl Into<String>) -> SimPort {
        let name = name.into();
        let mut state = self.handle.inner.lock();
        let now = state.clock();
        let notices = state.notices_from(now).into();
        let index = state.ports.len();
        state.ports.push(PortState {
            name: name.clone(),
            attached: true,
            tx: VecDeque::new(),
            rx: VecDeque::new(),
            notices,
            filters: None,
            causal: now,
            last_at: now,
            last_sent: now,
            stats: PortStats::default(),
            waker: None,
        });
        drop(state);
        SimPort {
            handle: Arc::clone(&self.handle),
            index,
            name,
        }
    }

    /// A receiver of every frame transmitted from now on.
    pub fn tap(&self) -> SimTap {
        let mut state = self.handle.inner.lock();
        let index = state.taps.len();
        state.taps.push(TapQueue {
            open: true,
            ..TapQueue::default()
        });
        SimTap {
            inner: Arc::clone(&self.handle.inner),
            index,
        }
    }

    /// Counters so far.
    pub fn stats(&self) -> SimStats {
        self.handle.inner.lock().stats()
    }

    /// Replaces the injected faults. A bus-off period is measured from the bus's creation; its
    /// notices are rescheduled for every port.
    pub fn set_faults(&self, faults: SimFaults) {
        let mut state = self.handle.inner.lock();
        let now = state.clock();
        state.faults = faults.bounded();
        state.bus_off = bus_off_window(&state.faults);
        let notices = state.notices_from(now);
        for port in &mut state.ports {
            port.notices.retain(|notice| notice.at <= now);
            port.notices.extend(notices.iter().copied());
            port.wake();
        }
    }

    /// The current virtual time as a receive timestamp.
    pub fn now(&self) -> Timestamp {
        let mut state = self.handle.inner.lock();
        let now = state.clock();
        state.timestamp(now)
    }

    /// Shuts the bus down: every `send` and `recv` returns [`Error::Closed`] from now on.
    pub fn shutdown(&self) {
        let mut state = self.handle.inner.lock();
        state.closed = true;
        for port in &mut state.ports {
            port.wake();
        }
        state.wake_taps();
        state.wake_driver();
    }
}

/// A node's connection to a [`SimBus`].
pub struct SimPort {
    handle: Arc<Handle>,
    index: usize,
    name: String,
}

impl std::fmt::Debug for SimPort {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimPort")
            .field("bus", &self.handle.inner.name)
            .field("name", &self.name)
            .finish_non_exhaustive()
    }
}

impl SimPort {
    /// This port's counters.
    pub fn stats(&self) -> PortStats {
        self.handle.inner.lock().ports[self.index].stats
    }

    /// The name of the bus this port is attached to.
    pub fn bus_name(&self) -> &str {
        &self.handle.inner.name
    }

    /// A receive item if one is due, without waiting.
    ///
    /// `None` when nothing is due yet; otherwise what [`Bus::recv`] would return.
    pub fn try_recv(&mut self) -> Option<Result<Received, Error>> {
        match self.poll_item(None) {
            Poll::Ready(result) => Some(result),
            Poll::Later(_) | Poll::Empty => None,
        }
    }

    /// The next due item; otherwise registers `waker` (if given) for a wake-up on delivery.
    fn poll_item(&mut self, waker: Option<&Waker>) -> Poll {
        let mut state = self.handle.inner.lock();
        if state.closed {
            return Poll::Ready(Err(Error::Closed));
        }
        let next = state.ports[self.index].next_time();
        // Most items are due by the last clock reading anyone took; read the clock only if not.
        let due = next.filter(|&at| {
            state.processable(at, state.clock_floor) || {
                let now = state.clock();
                state.processable(at, now)
            }
        });
        let Some(at) = due else {
            if let Some(waker) = waker {
                let port = &mut state.ports[self.index];
                if !port.waker.as_ref().is_some_and(|old| old.will_wake(waker)) {
                    port.waker = Some(waker.clone());
                }
            }
            return match next {
                Some(at) => Poll::Later(state.instant(state.wake_target(at))),
                None => Poll::Empty,
            };
        };
        let timestamp = state.timestamp(at);
        let port = &mut state.ports[self.index];
        let Some(item) = port.pop_next() else {
            return Poll::Empty;
        };
        port.causal = port.causal.max(item.at);
        Poll::Ready(match item.event {
            Event::Frame(frame) => Ok(Received { frame, timestamp }),
            Event::BusOff => Err(Error::BusOff),
            Event::Restarted => Err(Error::Restarted),
        })
    }

    /// Queues `frame`, on an ideal bus as sent at `at` if given (see [`Bus::send_at`]).
    fn send_now(&mut self, frame: &Frame, at: Option<Timestamp>) -> Result<(), Error> {
        let inner = &self.handle.inner;
        let mut guard = inner.lock();
        let state = &mut *guard;
        let index = self.index;
        let reject = if state.closed {
            Some(Error::Closed)
        } else if frame.is_fd() && !state.fd {
            Some(Error::Unsupported("CAN FD frame on a classic CAN bus"))
        } else {
            None
        };
        if let Some(error) = reject {
            state.ports[index].stats.tx_rejected += 1;
            return Err(error);
        }
        let as_fd = (state.fd_frames && !frame.is_fd() && !frame.is_remote())
            .then(|| Frame::fd_with_flags(frame.id(), frame.data(), true, false))
            .flatten();
        let frame = as_fd.as_ref().unwrap_or(frame);
        let causal = state.ports[index].causal;
        // A stamp in the past, but never before this port's previous frame (its frames stay in
        // order on the wire and in the taps).
        let backdated = at
            .filter(|_| state.ideal)
            .map(|at| state.time_of(at).max(state.ports[index].last_sent));
        let enqueued = match backdated {
            // Already passed by the last clock reading: no need to read the clock again.
            Some(at) if at <= state.clock_floor.max(causal) => at,
            _ => {
                let now = state.clock();
                let enqueued = now.max(causal);
                backdated.map_or(enqueued, |at| at.min(enqueued))
            }
        };
        state.ports[index].last_sent = enqueued;
        if state.in_bus_off(enqueued) {
            state.ports[index].stats.tx_rejected += 1;
            return Err(Error::BusOff);
        }
        if state.draw(state.faults.drop_probability) {
            state.dropped += 1;
            state.ports[index].stats.tx_dropped += 1;
            return Ok(());
        }
        if state.ideal {
            state.ports[index].stats.tx_frames += 1;
            state.frames += 1;
            let corrupted = state.draw(state.faults.corrupt_probability);
            let record = TapRecord {
                timestamp: state.timestamp(enqueued),
                frame: *frame,
                sender: index,
                corrupted,
            };
            state.tap(record);
            if corrupted {
                state.corrupted += 1;
                state.ports[index].stats.tx_corrupted += 1;
            } else {
                state.deliver(index, frame, enqueued);
            }
            return Ok(());
        }
        if state.ports[index].tx.len() >= state.tx_capacity {
            state.ports[index].stats.tx_rejected += 1;
            return Err(Error::TxQueueFull);
        }
        state.ports[index].tx.push_back(Pending {
            frame: *frame,
            enqueued,
        });
        if state.driver.is_none() {
            let Ok(runtime) = tokio::runtime::Handle::try_current() else {
                state.ports[index].tx.pop_back();
                state.ports[index].stats.tx_rejected += 1;
                return Err(Error::Unsupported(
                    "simulated bus used outside a tokio runtime",
                ));
            };
            let task = runtime.spawn(drive(Arc::clone(inner)));
            state.driver = Some(task.abort_handle());
        }
        state.wake_driver();
        Ok(())
    }
}

enum Poll {
    Ready(Result<Received, Error>),
    Later(Instant),
    Empty,
}

impl Drop for SimPort {
    fn drop(&mut self) {
        let mut state = self.handle.inner.lock();
        if let Some(port) = state.ports.get_mut(self.index) {
            port.attached = false;
            port.rx.clear();
            port.notices.clear();
        }
    }
}

impl Bus for SimPort {
    /// Queues `frame` for transmission; never waits.
    ///
    /// # Errors
    ///
    /// [`Error::TxQueueFull`], [`Error::BusOff`] during a bus-off period,
    /// [`Error::Unsupported`] for an FD frame on a classic bus, [`Error::Closed`].
    async fn send(&mut self, frame: &Frame) -> Result<(), Error> {
        self.send_now(frame, None)
    }

    /// On an ideal bus, queues `frame` as sent at `at`: its receivers get it with that
    /// timestamp. `at` is clamped to the port's clock ([`Bus::now`]) and to its previous send,
    /// so frames stay in order and nothing is sent from the future. On a timed bus the frame is
    /// sent now: arbitration cannot be replayed.
    ///
    /// # Errors
    ///
    /// As [`Bus::send`].
    async fn send_at(&mut self, frame: &Frame, at: Timestamp) -> Result<(), Error> {
        self.send_now(frame, Some(at))
    }

    /// True on an ideal bus (the plant link).
    fn can_send_at(&self) -> bool {
        self.handle.inner.lock().ideal
    }

    /// The next frame (or bus-off/restart notice) for this port. Cancel-safe: a frame is only
    /// taken from the queue when it is returned.
    async fn recv(&mut self) -> Result<Received, Error> {
        let mut timer: Option<Pin<Box<Sleep>>> = None;
        poll_fn(|cx| {
            loop {
                match self.poll_item(Some(cx.waker())) {
                    Poll::Ready(result) => return TaskPoll::Ready(result),
                    Poll::Empty => return TaskPoll::Pending,
                    Poll::Later(at) => {
                        let timer =
                            timer.get_or_insert_with(|| Box::pin(tokio::time::sleep_until(at)));
                        if timer.deadline() != at {
                            timer.as_mut().reset(at);
                        }
                        if timer.as_mut().poll(cx).is_pending() {
                            return TaskPoll::Pending;
                        }
                        // The item's time has come: take it.
                    }
                }
            }
        })
        .await
    }

    /// [`SimPort::try_recv`]: no future, no wake-up arranged.
    async fn recv_if_ready(&mut self) -> Option<Result<Received, Error>> {
        self.try_recv()
    }

    fn set_filters(&mut self, filters: &[Filter]) -> Result<(), Error> {
        let mut state = self.handle.inner.lock();
        state.ports[self.index].filters = Some(filters.to_vec());
        Ok(())
    }

    fn name(&self) -> &str {
        &self.name
    }

    fn now(&self) -> Timestamp {
        let mut state = self.handle.inner.lock();
        let now = state.clock().max(state.ports[self.index].causal);
        state.timestamp(now)
    }
}

#[cfg(test)]
mod test {
    use embedded_can::{Frame as _, StandardId};

    use super::*;

    fn fd(id: u16, byte: u8) -> Frame {
        Frame::fd(StandardId::new(id).unwrap(), &[byte; 48]).unwrap()
    }

    fn classic(id: u16, byte: u8) -> Frame {
        Frame::new(StandardId::new(id).unwrap(), &[byte]).unwrap()
    }

    fn ms(v: u64) -> Duration {
        Duration::from_millis(v)
    }

    #[tokio::test(start_paused = true)]
    async fn an_ideal_link_stamps_frames_with_past_instants_in_order() {
        let config = SimConfig::ideal_fd("vcan1");
        let epoch = config.epoch;
        let link = SimBus::new(config);
        let mut drive = link.port("drive");
        let mut encoders = link.port("encoders");
        let mut tap = link.tap();
        assert!(drive.can_send_at());
        tokio::time::sleep(ms(10)).await;
        let stamp = |t: Duration| Timestamp::new(epoch + t);
        // Three steps computed at 10 ms: 8, 9 and 10 ms. One stamped in the future is sent now,
        // one before the previous frame goes at the previous frame's instant.
        for (byte, t) in [
            (8, ms(8)),
            (9, ms(9)),
            (10, ms(10)),
            (11, ms(15)),
            (12, ms(1)),
        ] {
            drive.send_at(&fd(0x010, byte), stamp(t)).await.unwrap();
        }
        let want = [ms(8), ms(9), ms(10), ms(10), ms(10)];
        for (byte, t) in (8..).zip(want) {
            let rx = encoders.try_recv().expect("delivered at once").unwrap();
            assert_eq!((rx.frame.data()[0], rx.timestamp), (byte, stamp(t)));
            let record = tap.try_recv().expect("tapped");
            assert_eq!((record.frame.data()[0], record.timestamp), (byte, stamp(t)));
        }
        assert!(encoders.try_recv().is_none());
        // A plain send afterwards is stamped now, as ever.
        drive.send(&fd(0x010, 13)).await.unwrap();
        assert_eq!(
            encoders.try_recv().unwrap().unwrap().timestamp,
            stamp(ms(10))
        );
    }

    #[tokio::test(start_paused = true)]
    async fn a_timed_bus_sends_at_now_whatever_the_stamp() {
        let config = SimConfig::classic("vcan0", 1_000_000);
        let epoch = config.epoch;
        let bus = SimBus::new(config);
        let mut a = bus.port("a");
        let mut b = bus.port("b");
        assert!(!a.can_send_at());
        tokio::time::sleep(ms(10)).await;
        a.send_at(&classic(0x123, 1), Timestamp::new(epoch + ms(2)))
            .await
            .unwrap();
        let rx = b.recv().await.unwrap();
        // End of frame of a 1-byte classic frame at 1 Mbit/s, sent at 10 ms.
        let eof = rx
            .timestamp
            .saturating_since(Timestamp::new(epoch + ms(10)));
        assert!(
            eof > Duration::ZERO && eof < Duration::from_micros(100),
            "{eof:?}"
        );
    }

    /// On an FD bus with `fd_frames`, a classic 8-byte frame goes on the wire as an FD frame
    /// with BRS: the receiver and the tap get that frame, ending at its FD transmission time.
    #[tokio::test(start_paused = true)]
    async fn fd_frames_puts_classic_frames_on_the_wire_as_fd_with_brs() {
        let config = SimConfig {
            fd: true,
            fd_frames: true,
            data_bitrate: 5_000_000,
            ..SimConfig::classic("vcan0", 1_000_000)
        };
        let epoch = config.epoch;
        let bus = SimBus::new(config);
        let mut a = bus.port("a");
        let mut b = bus.port("b");
        let mut tap = bus.tap();
        tokio::time::sleep(ms(10)).await;
        let sent = Frame::new(StandardId::new(0x181).unwrap(), &[0x55; 8]).unwrap();
        a.send(&sent).await.unwrap();
        let rx = b.recv().await.unwrap();
        let want = Frame::fd_with_flags(sent.id(), sent.data(), true, false).unwrap();
        assert_eq!(rx.frame, want);
        assert!(rx.frame.is_fd() && rx.frame.brs());
        assert_eq!(tap.try_recv().unwrap().frame, want);
        let on_wire = want.transmission_time(1_000_000, 5_000_000);
        let intermission = Duration::from_micros(3);
        let eof = rx
            .timestamp
            .saturating_since(Timestamp::new(epoch + ms(10)));
        assert_eq!(eof, on_wire - intermission);
        assert!(
            on_wire < sent.transmission_time(1_000_000, 0) * 2 / 3,
            "{on_wire:?}"
        );
        // A remote frame stays classic.
        let remote = Frame::new_remote(StandardId::new(0x701).unwrap(), 1).unwrap();
        a.send(&remote).await.unwrap();
        let rx = b.recv().await.unwrap();
        assert!(rx.frame.is_remote() && !rx.frame.is_fd());
    }

    #[tokio::test(start_paused = true)]
    async fn taps_wait_for_records_and_end_after_shutdown() {
        let link = SimBus::new(SimConfig::ideal_fd("vcan1"));
        let mut a = link.port("a");
        let mut tap = link.tap();
        let dropped = link.tap();
        drop(dropped);
        let reader = tokio::spawn(async move {
            let mut bytes = Vec::new();
            while let Some(record) = tap.recv().await {
                bytes.push(record.frame.data()[0]);
            }
            bytes
        });
        for byte in 0..3 {
            a.send(&fd(0x010, byte)).await.unwrap();
            tokio::time::sleep(ms(1)).await;
        }
        link.shutdown();
        assert_eq!(reader.await.unwrap(), [0, 1, 2]);
    }

    #[tokio::test(start_paused = true)]
    async fn a_full_tap_counts_overruns() {
        let link = SimBus::new(SimConfig {
            tap_capacity: 2,
            ..SimConfig::ideal_fd("vcan1")
        });
        let mut a = link.port("a");
        let mut tap = link.tap();
        for byte in 0..5 {
            a.send(&fd(0x010, byte)).await.unwrap();
        }
        assert_eq!(link.stats().tap_overruns, 3);
        assert_eq!(tap.try_recv().unwrap().frame.data()[0], 0);
        assert_eq!(tap.try_recv().unwrap().frame.data()[0], 1);
        assert!(tap.try_recv().is_none());
    }

    #[tokio::test(start_paused = true)]
    async fn a_tap_ends_when_the_bus_is_gone() {
        let link = SimBus::new(SimConfig::ideal_fd("vcan1"));
        let mut a = link.port("a");
        let mut tap = link.tap();
        a.send(&fd(0x010, 7)).await.unwrap();
        drop(a);
        drop(link);
        assert_eq!(tap.recv().await.map(|r| r.frame.data()[0]), Some(7));
        assert_eq!(tap.recv().await, None);
    }
}
