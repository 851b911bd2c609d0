//! The node loop: the only code of the emulators that touches tokio and the buses.
//!
//! Time base: the control bus's clock ([`Bus::now`]) for timers and the receive timestamps
//! the transport gives for frames. On SocketCAN both are the kernel's realtime clock, so a
//! frame's receive time and the node's timers need no offset between them; on the simulated
//! bus both are its virtual time, and `now` is never earlier than the last frame received, so
//! node time never runs backwards across a frame. The node sees the time since the loop
//! started.

use std::future::{Future, pending};
use std::time::Duration;

use bus::gated::Gated;
use bus::{Bus, Frame, Received, Timestamp};
use protocol::plant_link::{self, PlantState, plant_state_id};
use rig::ConfigError;
use tokio::time::{Instant, sleep_until};

use crate::node::{Node, NodeOutput};
use crate::truth::{LinkCoverage, PlantSampler, PlantServer, TruthSource};

/// Why [`serve`] stopped early.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The configuration is unusable for the node.
    #[error("{0}")]
    Config(#[from] ConfigError),
    /// A bus failed for good, or refused the receive filters.
    #[error("{bus}: {source}")]
    Bus {
        /// The bus name.
        bus: String,
        /// The transport error.
        #[source]
        source: bus::Error,
    },
}

/// What a run did, for the log at exit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServeSummary<R> {
    /// What the node counted.
    pub report: R,
    /// Frames sent on the control bus.
    pub frames_sent: u64,
    /// Control-bus frames the bus refused (transmit queue full, bus-off, link down).
    pub send_failures: u64,
    /// Plant states published on the plant link.
    pub plant_states_sent: u64,
    /// Plant states the plant link refused.
    pub plant_send_failures: u64,
    /// Non-fatal errors either bus reported (error frames, bus-off, link down).
    pub bus_errors: u64,
    /// Samples taken without the plant states of their instant: the plant link brought them
    /// not within [`Node::plant_link_wait`].
    pub link_waits_given_up: u64,
}

/// How often a send that keeps failing is logged again, with the count since the last log.
pub const SEND_WARNING_INTERVAL: Duration = Duration::from_secs(5);

/// Send failures of one bus, logged once and then as a count every
/// [`SEND_WARNING_INTERVAL`], so that a 1 kHz stream into a full queue cannot flood the log.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SendWarnings {
    failures: u64,
    unreported: u64,
    reported_at: Option<Timestamp>,
}

impl SendWarnings {
    /// Count a failure at `now`; return how many failures to log now, if it is time to.
    pub fn failed(&mut self, now: Timestamp) -> Option<u64> {
        self.failures += 1;
        self.unreported += 1;
        let due = self
            .reported_at
            .is_none_or(|at| now.saturating_since(at) >= SEND_WARNING_INTERVAL);
        due.then(|| {
            self.reported_at = Some(now);
            std::mem::take(&mut self.unreported)
        })
    }

    /// Every failure counted.
    pub fn failures(&self) -> u64 {
        self.failures
    }
}

type Item = Result<Received, bus::Error>;

/// The instant a control-bus frame stands for: when it was received.
fn received_at(rx: &Received) -> Timestamp {
    rx.timestamp
}

/// The instant a plant-link frame stands for: when its state was true, by the stamp the
/// publisher gave it, never later than its receipt (a clock ahead of this one); its receipt
/// when it carries no stamp.
fn state_at(rx: &Received) -> Timestamp {
    plant_link::Packet::new_checked(rx.frame.data())
        .map(|p| p.stamp_ns())
        .ok()
        .filter(|&ns| ns != 0)
        .map_or(rx.timestamp, |ns| {
            Timestamp::from_nanos(ns).min(rx.timestamp)
        })
}

/// A bus and the item read from it ahead of its turn.
struct Held<B> {
    bus: B,
    item: Option<Item>,
}

impl<B: Bus> Held<B> {
    async fn recv(&mut self) -> Item {
        match self.item.take() {
            Some(item) => item,
            None => self.bus.recv().await,
        }
    }

    /// The next item already received whose `instant` is no later than `until` (any, for
    /// `None`; errors at once); a later one is held for its turn.
    async fn ready_until(
        &mut self,
        until: Option<Timestamp>,
        instant: fn(&Received) -> Timestamp,
    ) -> Option<Item> {
        let item = match self.item.take() {
            Some(item) => item,
            None => self.bus.recv_if_ready().await?,
        };
        if matches!((&item, until), (Ok(rx), Some(until)) if instant(rx) > until) {
            self.item = Some(item);
            return None;
        }
        Some(item)
    }

    fn error(&self, source: bus::Error) -> RunError {
        RunError::Bus {
            bus: self.bus.name().to_owned(),
            source,
        }
    }
}

struct Io<C, P> {
    control: Held<C>,
    plant_link: Held<P>,
    /// The plant link carries states to this node.
    listen_plant_link: bool,
    /// What the plant link has brought, for the wait before a sample.
    coverage: LinkCoverage,
    /// Samples taken after [`Node::plant_link_wait`] without the states of their instant.
    link_waits_given_up: u64,
    server: Option<PlantServer>,
    sampler: Option<PlantSampler>,
    /// The stamp of the last state taken from the sampler.
    sampled: Option<Timestamp>,
    /// The control bus's clock when the loop started: node time zero.
    t0: Timestamp,
    /// Node calls have run up to this instant.
    reached: Timestamp,
    /// One output for every call: its buffers are reused.
    out: NodeOutput,
    frames_sent: u64,
    plant_states_sent: u64,
    bus_errors: u64,
    control_warnings: SendWarnings,
    plant_warnings: SendWarnings,
}

impl<C: Bus, P: Bus> Io<C, P> {
    fn since_start(&self, t: Timestamp) -> Duration {
        t.saturating_since(self.t0)
    }

    fn now(&self) -> Duration {
        self.since_start(self.control.bus.now())
    }

    /// Run one node call at `now` and send what it produced.
    async fn call<N: Node>(
        &mut self,
        node: &mut N,
        now: Duration,
        f: impl FnOnce(&mut N, Duration, &mut NodeOutput),
    ) -> Result<(), RunError> {
        self.out.clear();
        f(node, now, &mut self.out);
        self.reached = self.reached.max(self.t0 + now);
        self.flush().await
    }

    /// Send the control frames, then the plant states, each stamped with its own instant
    /// where the plant link honours stamps ([`Bus::send_at`]), sent now where it does not.
    async fn flush(&mut self) -> Result<(), RunError> {
        for frame in &self.out.control {
            match self.control.bus.send(frame).await {
                Ok(()) => self.frames_sent += 1,
                Err(e) if e.is_fatal() => return Err(self.control.error(e)),
                Err(e) => {
                    if let Some(n) = self.control_warnings.failed(self.control.bus.now()) {
                        let bus = self.control.bus.name();
                        tracing::warn!(bus, frame = %frame, failures = n, "not sent: {e}");
                    }
                }
            }
        }
        let t0 = self.t0;
        let stamped = |state: PlantState, at: Duration| PlantState {
            stamp_ns: (t0 + at).as_nanos(),
            ..state
        };
        for &(at, state, block) in &self.out.plant_link {
            let state = stamped(state, at);
            // `embedded_can::Frame::new` keeps `bus::Frame` to classic frames; the plant link
            // is CAN FD.
            let frame = plant_state_id(block)
                .and_then(|id| Frame::fd(embedded_can::StandardId::from(id), &state.to_bytes()));
            let sent = match frame {
                Some(frame) => self.plant_link.bus.send_at(&frame, self.t0 + at).await,
                None => Err(bus::Error::Unsupported(
                    "a plant state of a rig block without a plant-link ID",
                )),
            };
            match sent {
                Ok(()) => self.plant_states_sent += 1,
                Err(e) if e.is_fatal() => return Err(self.plant_link.error(e)),
                Err(e) => {
                    if let Some(n) = self.plant_warnings.failed(self.control.bus.now()) {
                        let bus = self.plant_link.bus.name();
                        tracing::warn!(bus, failures = n, "plant state not sent: {e}");
                    }
                }
            }
        }
        for event in &self.out.events {
            tracing::warn!(bus = self.control.bus.name(), "{event}");
        }
        if let Some(server) = &self.server {
            let published =
                (self.out.plant_link.iter()).map(|&(at, s, _)| (t0 + at, stamped(s, at)));
            server.advanced(self.reached, published);
        }
        Ok(())
    }

    fn bus_error(&mut self, bus: &str, e: bus::Error) {
        self.bus_errors += 1;
        tracing::warn!(bus, "{e}");
    }

    /// Handle a control-bus item: the plant states up to it first, then the truth at its
    /// instant if the node samples on it.
    async fn on_control<N: Node>(&mut self, node: &mut N, item: Item) -> Result<(), RunError> {
        let rx = match item {
            Ok(rx) => rx,
            Err(e) if e.is_fatal() => return Err(self.control.error(e)),
            Err(e) => {
                let bus = self.control.bus.name().to_owned();
                self.bus_error(&bus, e);
                return Ok(());
            }
        };
        if self.listen_plant_link {
            self.take_plant_link(node, Some(rx.timestamp)).await?;
            if node.samples_on(&rx.frame) && !node.plant_link_wait().is_zero() {
                self.await_link(node, rx.timestamp).await?;
            }
        }
        if self.sampler.is_some() && node.samples_on(&rx.frame) {
            self.sample(node, rx.timestamp).await;
        }
        let now = self.since_start(rx.timestamp);
        self.call(node, now, |node, now, out| node.handle(now, &rx.frame, out))
            .await
    }

    /// Before a sample at `at`: wait for the plant states still due up to `at`
    /// ([`LinkCoverage::covers`]), until [`Node::plant_link_wait`] after `at` at most.
    async fn await_link<N: Node>(&mut self, node: &mut N, at: Timestamp) -> Result<(), RunError> {
        let give_up = at + node.plant_link_wait();
        while !self.coverage.covers(at) {
            // What already came needs no timer (a timer costs a tick of tokio's clock even
            // when it is due): a node working off a backlog never waits.
            let ready = self.plant_link.ready_until(None, state_at).await;
            let left = give_up.saturating_since(self.control.bus.now());
            let item = match ready {
                Some(item) => item,
                None if left.is_zero() => {
                    self.link_waits_given_up += 1;
                    return Ok(());
                }
                None => match tokio::time::timeout(left, self.plant_link.recv()).await {
                    Ok(item) => item,
                    Err(_) => {
                        self.link_waits_given_up += 1;
                        return Ok(());
                    }
                },
            };
            if matches!(&item, Ok(rx) if state_at(rx) > at) {
                // The publisher has passed the instant: what came before it is all there is.
                self.plant_link.item = Some(item);
                return Ok(());
            }
            self.on_plant_link(node, item).await?;
        }
        Ok(())
    }

    /// Hand a plant-link item to the node, at the instant its state was true.
    async fn on_plant_link<N: Node>(&mut self, node: &mut N, item: Item) -> Result<(), RunError> {
        match item {
            Ok(rx) => {
                let at = state_at(&rx);
                self.coverage.took(rx.frame.raw_id(), at);
                let now = self.since_start(at);
                self.call(node, now, |node, now, out| {
                    node.handle_plant_link(now, &rx.frame, out);
                })
                .await
            }
            Err(e) if e.is_fatal() => Err(self.plant_link.error(e)),
            Err(e) => {
                let bus = self.plant_link.bus.name().to_owned();
                self.bus_error(&bus, e);
                Ok(())
            }
        }
    }

    /// Take every plant state already received and stamped no later than `until` (all of
    /// them for `None`); a later one waits for its turn.
    async fn take_plant_link<N: Node>(
        &mut self,
        node: &mut N,
        until: Option<Timestamp>,
    ) -> Result<(), RunError> {
        while let Some(item) = self.plant_link.ready_until(until, state_at).await {
            self.on_plant_link(node, item).await?;
        }
        Ok(())
    }

    /// Give the node the true state at `at` from the sampler.
    async fn sample<N: Node>(&mut self, node: &mut N, at: Timestamp) {
        let Some(sampler) = &mut self.sampler else {
            return;
        };
        if let Some((stamp, state)) = sampler.state_at(at).await
            && self.sampled != Some(stamp)
        {
            self.sampled = Some(stamp);
            node.take_plant_state(self.since_start(stamp), &state);
        }
    }

    /// A sampler waits for the state at `at`: handle this node's frames up to `at`, in order,
    /// then advance the node to `at`.
    async fn on_request<N: Node>(&mut self, node: &mut N, at: Timestamp) -> Result<(), RunError> {
        while let Some(item) = self.control.ready_until(Some(at), received_at).await {
            self.on_control(node, item).await?;
        }
        if self.reached < at {
            let now = self.since_start(at);
            self.call(node, now, N::poll).await?;
        } else if let Some(server) = &self.server {
            server.advanced(at, []);
        }
        Ok(())
    }
}

async fn requested(server: &mut Option<PlantServer>) -> Timestamp {
    match server {
        Some(server) => server.requested().await,
        None => pending().await,
    }
}

/// How far past its deadline a node's timer may fall behind frames that keep arriving before
/// it runs ahead of them: beyond tokio's 1 ms timer resolution.
const OVERDUE: Duration = Duration::from_millis(2);

/// Serve `node` on the control bus and the plant link until `shutdown` completes or a bus
/// fails for good.
///
/// Frames of the two buses are handled in timestamp order: the plant states stamped up to a
/// control frame are taken before it, a later one only after. With [`TruthSource::Serve`] the
/// node steps on demand and answers the hub's samplers; with [`TruthSource::Sample`] it takes
/// the truth from the hub at each sampling instant and listens to nothing on the plant link.
///
/// # Errors
/// [`RunError::Bus`] when a bus is closed or refuses the filters. Other bus errors are
/// logged, counted and survived.
pub async fn serve<N: Node, C: Bus, P: Bus>(
    mut node: N,
    control: C,
    plant_link: P,
    truth: TruthSource,
    shutdown: impl Future<Output = ()>,
) -> Result<ServeSummary<N::Report>, RunError> {
    let (server, sampler) = match truth {
        TruthSource::Link => (None, None),
        TruthSource::Serve(server) => (Some(server), None),
        TruthSource::Sample(sampler) => (None, Some(sampler)),
    };
    if server.is_some() {
        node.step_on_demand();
    }
    let plant_filters = match sampler {
        Some(_) => Vec::new(),
        None => node.plant_link_filters(),
    };
    let t0 = control.now();
    let mut io = Io {
        control: Held {
            bus: control,
            item: None,
        },
        plant_link: Held {
            bus: plant_link,
            item: None,
        },
        listen_plant_link: !plant_filters.is_empty(),
        coverage: LinkCoverage::default(),
        link_waits_given_up: 0,
        server,
        sampler,
        sampled: None,
        t0,
        reached: t0,
        out: NodeOutput::default(),
        frames_sent: 0,
        plant_states_sent: 0,
        bus_errors: 0,
        control_warnings: SendWarnings::default(),
        plant_warnings: SendWarnings::default(),
    };
    io.control
        .bus
        .set_filters(&node.control_filters())
        .map_err(|e| io.control.error(e))?;
    io.plant_link
        .bus
        .set_filters(&plant_filters)
        .map_err(|e| io.plant_link.error(e))?;
    tracing::info!(
        control = io.control.bus.name(),
        plant_link = io.plant_link.bus.name(),
        truth = match (&io.server, &io.sampler) {
            (Some(_), _) => "served in process",
            (_, Some(_)) => "sampled in process",
            _ => "plant link",
        },
        "{} up",
        N::NAME
    );

    io.call(&mut node, Duration::ZERO, N::boot).await?;
    tokio::pin!(shutdown);
    let mut shutdown = Gated::new(shutdown);
    // One timer, moved only when the deadline changes: re-arming costs more than the check.
    let timer = sleep_until(Instant::now());
    tokio::pin!(timer);
    let mut armed = None;
    let mut ran_overdue = false;
    loop {
        let deadline = node.next_deadline();
        if deadline != armed {
            armed = deadline;
            if let Some(deadline) = deadline {
                let wait = deadline.saturating_sub(io.now());
                timer.as_mut().reset(Instant::now() + wait);
            }
        }
        enum Wake {
            Control(Item),
            PlantLink(Item),
            Request(Timestamp),
            Timer,
        }
        // Frames go first (the select prefers them), but a backlog of them must not starve
        // the timers: a deadline passed by more than [`OVERDUE`] runs before the next frame,
        // once (a deadline the node keeps waits for the select again, so frames and timers
        // take turns). Where frames are handled as they come (virtual time) none is that late.
        let overdue =
            !ran_overdue && deadline.is_some_and(|d| io.now().saturating_sub(d) > OVERDUE);
        ran_overdue = overdue;
        let wake = if overdue {
            Wake::Timer
        } else {
            tokio::select! {
                biased;
                () = &mut shutdown => break,
                item = io.control.recv() => Wake::Control(item),
                item = io.plant_link.recv(), if io.listen_plant_link => Wake::PlantLink(item),
                at = requested(&mut io.server) => Wake::Request(at),
                () = &mut timer, if deadline.is_some() => Wake::Timer,
            }
        };
        match wake {
            Wake::Control(item) => io.on_control(&mut node, item).await?,
            Wake::PlantLink(item) => {
                io.on_plant_link(&mut node, item).await?;
                // The rest of a burst (no control item was waiting before it).
                io.take_plant_link(&mut node, None).await?;
            }
            Wake::Request(at) => io.on_request(&mut node, at).await?,
            Wake::Timer => {
                if io.sampler.is_some() && node.samples_on_poll() {
                    let at = io.control.bus.now();
                    io.sample(&mut node, at).await;
                }
                let now = io.now();
                io.call(&mut node, now, N::poll).await?;
                // A deadline the node kept is due again at once.
                armed = None;
            }
        }
    }

    // A bus that is already gone cannot take the last words; the summary still counts.
    let now = io.now();
    let _ = io.call(&mut node, now, N::shutdown).await;
    let summary = ServeSummary {
        report: node.report(),
        frames_sent: io.frames_sent,
        send_failures: io.control_warnings.failures(),
        plant_states_sent: io.plant_states_sent,
        plant_send_failures: io.plant_warnings.failures(),
        bus_errors: io.bus_errors,
        link_waits_given_up: io.link_waits_given_up,
    };
    tracing::info!(
        report = %summary.report,
        frames_sent = summary.frames_sent,
        send_failures = summary.send_failures,
        plant_states_sent = summary.plant_states_sent,
        plant_send_failures = summary.plant_send_failures,
        bus_errors = summary.bus_errors,
        link_waits_given_up = summary.link_waits_given_up,
        "{} stopped",
        N::NAME
    );
    Ok(summary)
}

#[cfg(test)]
mod test {
    use super::*;

    /// A control bus where a frame always waits (a backlog that never drains); each receive
    /// takes 0.5 ms of its clock. It ends the run after `left` receives.
    struct Backlog {
        now: Duration,
        left: u32,
        end: Option<tokio::sync::oneshot::Sender<()>>,
        sent: Vec<(Duration, Frame)>,
    }

    impl Bus for Backlog {
        async fn send(&mut self, frame: &Frame) -> Result<(), bus::Error> {
            self.sent.push((self.now, *frame));
            Ok(())
        }

        async fn recv(&mut self) -> Result<Received, bus::Error> {
            self.now += Duration::from_micros(500);
            self.left = self.left.saturating_sub(1);
            if self.left == 0 {
                if let Some(end) = self.end.take() {
                    let _ = end.send(());
                }
            }
            Ok(Received {
                frame: crate::testing::classic(0x7E0, &[]),
                timestamp: Timestamp::new(self.now),
            })
        }

        fn set_filters(&mut self, _: &[bus::Filter]) -> Result<(), bus::Error> {
            Ok(())
        }

        fn name(&self) -> &str {
            "backlog"
        }

        fn now(&self) -> Timestamp {
            Timestamp::new(self.now)
        }
    }

    /// A node with one timer: a heartbeat every 100 ms.
    struct Beating {
        next: Duration,
    }

    impl Node for Beating {
        type Report = &'static str;
        const NAME: &'static str = "beating";
        fn control_filters(&self) -> Vec<bus::Filter> {
            Vec::new()
        }
        fn boot(&mut self, now: Duration, _: &mut NodeOutput) {
            self.next = now + Duration::from_millis(100);
        }
        fn handle(&mut self, _: Duration, _: &Frame, _: &mut NodeOutput) {}
        fn poll(&mut self, now: Duration, out: &mut NodeOutput) {
            while self.next <= now {
                out.control.push(crate::testing::classic(0x705, &[0x05]));
                self.next += Duration::from_millis(100);
            }
        }
        fn next_deadline(&self) -> Option<Duration> {
            Some(self.next)
        }
        fn report(&self) -> &'static str {
            "beating"
        }
    }

    #[tokio::test]
    async fn a_backlog_of_frames_does_not_starve_the_timers() {
        let (end, ended) = tokio::sync::oneshot::channel();
        let mut control = Backlog {
            now: Duration::from_secs(1),
            left: 2000,
            end: Some(end),
            sent: Vec::new(),
        };
        let link = bus::sim::SimBus::new(bus::sim::SimConfig::ideal_fd("vcan1"));
        let node = Beating {
            next: Duration::ZERO,
        };
        serve(
            node,
            &mut control,
            link.port("node"),
            TruthSource::Link,
            async {
                let _ = ended.await;
            },
        )
        .await
        .expect("served");
        // 2000 frames of 0.5 ms: a second of the bus's clock, ten heartbeats, none late by
        // more than the overdue margin and a frame.
        let beats: Vec<Duration> = control.sent.iter().map(|(at, _)| *at).collect();
        assert!(beats.len() >= 9, "{} heartbeats in 1 s", beats.len());
        for pair in beats.windows(2) {
            let gap = pair[1] - pair[0];
            assert!(
                gap <= Duration::from_micros(103_000),
                "heartbeats {gap:?} apart"
            );
        }
    }

    #[test]
    fn a_failing_send_is_logged_once_then_counted_every_interval() {
        let mut warnings = SendWarnings::default();
        // A 1 kHz stream that fails for 12 s.
        let reports: Vec<(u64, u64)> = (0..12_000u64)
            .filter_map(|k| {
                let now = Timestamp::new(Duration::from_millis(k));
                warnings.failed(now).map(|n| (k, n))
            })
            .collect();
        assert_eq!(reports, [(0, 1), (5000, 5000), (10_000, 5000)]);
        assert_eq!(warnings.failures(), 12_000);
    }
}
