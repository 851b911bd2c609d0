//! The node loop: the only code here that touches tokio and the buses.

use std::future::Future;
use std::task::Poll;

use bus::gated::Gated;
use std::time::Duration;

use bus::{Bus, Filter, Frame, Received, Timestamp};
use protocol::id::CobId;
use protocol::plant_link::PLANT_STATE_ID;
use rig::{Config, ConfigError};
use tokio::time::{Instant, sleep_until};

use crate::emulator::{Counters, Emulator};
use crate::node::NodeStats;
use crate::setup::Setup;

/// Why [`run`] stopped early.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The configuration is unusable.
    #[error("{0}")]
    Config(#[from] ConfigError),
    /// A bus failed for good (or refused the receive filters).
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
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Summary {
    /// Frame counters of the pair.
    pub counters: Counters,
    /// Cart (or arm) encoder, pendulum encoder.
    pub nodes: [NodeStats; 2],
    /// Frames sent on the control bus.
    pub frames_sent: u64,
    /// Frames the control bus refused (transmit queue full, bus-off, link down).
    pub send_failures: u64,
    /// Non-fatal errors reported by either bus (error frames, bus-off, link down).
    pub bus_errors: u64,
    /// Control-bus frames handled while the plant link lagged behind them (with the exact
    /// clock only: a physics step ended before the frame, and its state had not come).
    pub truth_behind: u64,
}

/// How far a receive-time estimate may exceed the current offset before the offset follows it:
/// more than a simulated bus's lookahead (frames delivered up to 1 ms before their timestamp),
/// less than anything a real bus would queue.
const REBASE_THRESHOLD: Duration = Duration::from_millis(2);

/// The node's time base: time since the loop started, for timers and receive times alike.
enum TimeBase<K> {
    /// A clock in the buses' timestamp domain (the simulated bus's `now`): exact.
    Clock { clock: K, t0: Timestamp },
    /// No such clock: tokio's clock, with the offset to the receive timestamps learned from the
    /// frames. A frame is processed no earlier than received, so `timestamp − elapsed` is at
    /// most the offset; the first frame sets it and a clearly larger estimate (a frame that
    /// waited in the socket before the loop ran) raises it. Only differences of receive times
    /// enter the position extrapolation, where a constant error cancels.
    Estimated {
        start: Instant,
        offset: Option<Duration>,
    },
}

impl<K: Fn() -> Timestamp> TimeBase<K> {
    fn now(&self) -> Duration {
        match self {
            TimeBase::Clock { clock, t0 } => clock().saturating_since(*t0),
            TimeBase::Estimated { start, .. } => Instant::now().saturating_duration_since(*start),
        }
    }

    /// True for the buses' own clock (the simulated bus): timestamps and timers exact.
    fn is_exact(&self) -> bool {
        matches!(self, TimeBase::Clock { .. })
    }

    fn received_at(&mut self, timestamp: Timestamp) -> Duration {
        match self {
            TimeBase::Clock { t0, .. } => timestamp.saturating_since(*t0),
            TimeBase::Estimated { start, offset } => {
                let elapsed = Instant::now().saturating_duration_since(*start);
                let estimate = timestamp.since_epoch().saturating_sub(elapsed);
                let current = match *offset {
                    Some(current) if estimate <= current + REBASE_THRESHOLD => current,
                    _ => {
                        *offset = Some(estimate);
                        estimate
                    }
                };
                timestamp.since_epoch().saturating_sub(current)
            }
        }
    }

    /// The tokio instant at which the node time `t` is reached.
    fn instant_of(&self, t: Duration) -> Instant {
        let now = self.now();
        let instant = Instant::now();
        if t >= now {
            instant + (t - now)
        } else {
            instant
        }
    }
}

/// The control-bus frames the encoders listen to.
pub fn control_filters(setup: &Setup, sync_cob_id: CobId) -> Vec<Filter> {
    let mut filters = vec![
        Filter::standard(CobId::NMT.raw()),
        Filter::standard(sync_cob_id.raw()),
        // Heartbeats, for a consumer configured over SDO.
        Filter::standard_masked(0x700, 0x780),
    ];
    for encoder in setup.encoders() {
        filters.push(Filter::standard(CobId::sdo_rx(encoder.node).raw()));
    }
    filters
}

/// The control-bus frames on which an encoder samples its position: NMT commands (a reset),
/// SYNC (the TPDOs) and its SDO requests (a read of 0x6004, a preset).
pub fn sampling_filters(setup: &Setup, sync_cob_id: CobId) -> Vec<Filter> {
    let mut filters = vec![
        Filter::standard(CobId::NMT.raw()),
        Filter::standard(sync_cob_id.raw()),
    ];
    for encoder in setup.encoders() {
        filters.push(Filter::standard(CobId::sdo_rx(encoder.node).raw()));
    }
    filters
}

/// Run both encoders until `shutdown` completes or a bus fails for good.
///
/// For SocketCAN. Receive times are mapped to the loop's clock with an estimated offset
/// (exact to the receive latency on SocketCAN, to about 1 ms on a simulated bus); on a
/// simulated bus prefer [`run_with_clock`] with the bus's `now`.
///
/// # Errors
/// [`RunError::Config`] for an unusable configuration, [`RunError::Bus`] when a bus is closed
/// or refuses the filters. Other bus errors are logged, counted and survived.
pub async fn run<C: Bus, P: Bus>(
    config: Config,
    control: C,
    plant_link: P,
    shutdown: impl Future<Output = ()>,
) -> Result<Summary, RunError> {
    let time: TimeBase<fn() -> Timestamp> = TimeBase::Estimated {
        start: Instant::now(),
        offset: None,
    };
    serve(&config, control, plant_link, time, shutdown).await
}

/// Run both encoders with `clock` giving the present time in the buses' timestamp domain
/// (e.g. `move || sim_bus.now()`): receive times and timers then share one exact time base.
/// Both buses must stamp frames with that same clock.
///
/// Plant states and control frames are taken in timestamp order. A drive with lazy physics
/// publishes the steps up to a frame only once it has run for that frame; when a frame that
/// makes the encoders sample finds the plant link behind it, the loop lets the other tasks
/// run first and takes what they published ([`Summary::truth_behind`] counts the frames for
/// which that was not enough).
///
/// # Errors
/// As [`run`].
pub async fn run_with_clock<C: Bus, P: Bus>(
    config: Config,
    control: C,
    plant_link: P,
    clock: impl Fn() -> Timestamp,
    shutdown: impl Future<Output = ()>,
) -> Result<Summary, RunError> {
    let t0 = clock();
    serve(
        &config,
        control,
        plant_link,
        TimeBase::Clock { clock, t0 },
        shutdown,
    )
    .await
}

async fn serve<C: Bus, P: Bus, K: Fn() -> Timestamp>(
    config: &Config,
    mut control: C,
    mut plant_link: P,
    mut time: TimeBase<K>,
    shutdown: impl Future<Output = ()>,
) -> Result<Summary, RunError> {
    let setup = Setup::from_config(config)?;
    let mut emulator = Emulator::new(&setup);
    let bus_error = |bus: &str, source| RunError::Bus {
        bus: bus.to_owned(),
        source,
    };
    control
        .set_filters(&control_filters(&setup, config.catalogue.sync.cob_id))
        .map_err(|e| bus_error(control.name(), e))?;
    plant_link
        .set_filters(&[Filter::standard(PLANT_STATE_ID.raw())])
        .map_err(|e| bus_error(plant_link.name(), e))?;
    tracing::info!(
        control = control.name(),
        plant_link = plant_link.name(),
        cart_node = setup.cart.node.get(),
        pendulum_node = setup.pendulum.node.get(),
        "encoder emulator up"
    );

    // The frames on which an encoder samples: all it listens to but heartbeats.
    let sampling = sampling_filters(&setup, config.catalogue.sync.cob_id);
    let mut summary = Summary::default();
    let boot: Vec<Frame> = emulator.boot(time.now());
    send_all(&mut control, &boot, &mut summary).await?;
    tokio::pin!(shutdown);
    let mut shutdown = Gated::new(shutdown);
    // One timer, moved only when the deadline changes: re-arming costs more than the check.
    let timer = sleep_until(Instant::now());
    tokio::pin!(timer);
    let mut armed = None;
    // The timers change only when a node handles a frame or a timer, never with the truth.
    let mut deadline = emulator.next_deadline();
    let mut truth = Truth {
        step: Duration::from_secs_f64(1.0 / config.drive.physics_rate_hz),
        ..Truth::default()
    };

    loop {
        // The next control-bus item. The two buses are handled in time order: the plant
        // states stamped up to a control frame are taken before it is answered, a later one
        // only after.
        let received = if truth.ahead.is_some() {
            match control.recv_if_ready().await {
                Some(received) => received,
                None => {
                    if let Some(state) = truth.ahead.take() {
                        truth.take(state, &mut time, &mut emulator, &mut summary, &plant_link)?;
                    }
                    continue;
                }
            }
        } else {
            if armed != deadline {
                armed = deadline;
                if let Some(at) = deadline {
                    timer.as_mut().reset(time.instant_of(at));
                }
            }
            tokio::select! {
                biased;
                () = &mut shutdown => break,
                received = control.recv() => received,
                received = plant_link.recv() => {
                    truth.take(received, &mut time, &mut emulator, &mut summary, &plant_link)?;
                    // The rest of a burst (no control item was waiting before it).
                    truth
                        .drain(None, &mut time, &mut emulator, &mut summary, &mut plant_link)
                        .await?;
                    continue;
                }
                () = &mut timer, if deadline.is_some() => {
                    let frames: Vec<Frame> = emulator.poll(time.now());
                    deadline = emulator.next_deadline();
                    // A deadline the nodes kept is due again at once.
                    armed = None;
                    send_all(&mut control, &frames, &mut summary).await?;
                    continue;
                }
            }
        };
        let frames: Vec<Frame> = match received {
            Ok(rx) => {
                truth
                    .drain(
                        Some(rx.timestamp),
                        &mut time,
                        &mut emulator,
                        &mut summary,
                        &mut plant_link,
                    )
                    .await?;
                if time.is_exact()
                    && truth.behind(rx.timestamp)
                    && Filter::list_matches(Some(&sampling), &rx.frame)
                {
                    truth
                        .catch_up(
                            rx.timestamp,
                            &mut time,
                            &mut emulator,
                            &mut summary,
                            &mut plant_link,
                        )
                        .await?;
                }
                let t = time.received_at(rx.timestamp);
                let frames = emulator.handle_control(t, &rx.frame);
                deadline = emulator.next_deadline();
                frames
            }
            Err(e) if e.is_fatal() => return Err(bus_error(control.name(), e)),
            Err(e) => {
                summary.bus_errors += 1;
                tracing::warn!(bus = control.name(), "{e}");
                Vec::new()
            }
        };
        send_all(&mut control, &frames, &mut summary).await?;
        // A stop comes before whatever else is waiting, as at the top of the loop.
        if ready_now(&mut shutdown).await.is_some() {
            break;
        }
    }

    summary.counters = emulator.counters();
    summary.nodes = emulator.node_stats();
    tracing::info!(
        counters = %summary.counters,
        frames_sent = summary.frames_sent,
        send_failures = summary.send_failures,
        bus_errors = summary.bus_errors,
        cart_tpdos = summary.nodes[0].tpdos_sent,
        pendulum_tpdos = summary.nodes[1].tpdos_sent,
        suppressed = summary.nodes[0].tpdos_suppressed + summary.nodes[1].tpdos_suppressed,
        "encoder emulator stopped"
    );
    Ok(summary)
}

type Item = Result<Received, bus::Error>;

/// What the loop knows of the plant link: the stamp of the latest state taken, the physics
/// step (from the configuration: the drive publishes the newest state whenever it runs, and
/// every N-th step besides, so the stamps need not be a step apart), and a state read ahead
/// that belongs after the control frame being handled.
#[derive(Debug, Default)]
struct Truth {
    latest: Option<Timestamp>,
    step: Duration,
    ahead: Option<Item>,
}

impl Truth {
    /// Hand a plant-link item to the emulator.
    fn take<K: Fn() -> Timestamp, P: Bus>(
        &mut self,
        item: Item,
        time: &mut TimeBase<K>,
        emulator: &mut Emulator,
        summary: &mut Summary,
        plant_link: &P,
    ) -> Result<(), RunError> {
        match item {
            Ok(rx) => {
                self.latest = Some(rx.timestamp);
                let t = time.received_at(rx.timestamp);
                emulator.handle_plant_link(t, &rx.frame);
                Ok(())
            }
            Err(e) if e.is_fatal() => Err(RunError::Bus {
                bus: plant_link.name().to_owned(),
                source: e,
            }),
            Err(e) => {
                summary.bus_errors += 1;
                tracing::warn!(bus = plant_link.name(), "{e}");
                Ok(())
            }
        }
    }

    /// Take every plant state already delivered and stamped no later than `until` (all of
    /// them for `None`); keep the first later one for after.
    async fn drain<K: Fn() -> Timestamp, P: Bus>(
        &mut self,
        until: Option<Timestamp>,
        time: &mut TimeBase<K>,
        emulator: &mut Emulator,
        summary: &mut Summary,
        plant_link: &mut P,
    ) -> Result<(), RunError> {
        loop {
            let item = match self.ahead.take() {
                Some(item) => item,
                None => match plant_link.recv_if_ready().await {
                    Some(item) => item,
                    None => return Ok(()),
                },
            };
            if matches!((&item, until), (Ok(rx), Some(until)) if rx.timestamp > until) {
                self.ahead = Some(item);
                return Ok(());
            }
            self.take(item, time, emulator, summary, plant_link)?;
        }
    }

    /// True if a physics step ended after the latest state and no later than `at`, and no
    /// later state is at hand.
    fn behind(&self, at: Timestamp) -> bool {
        match (self.latest, &self.ahead) {
            (Some(latest), None) => latest + self.step <= at,
            _ => false,
        }
    }

    /// With the exact clock, the drive publishes the steps up to every frame that makes an
    /// encoder sample, once it has run for that frame; it may not have yet. Let it (the other
    /// tasks woken by the frame run before a yielded one resumes), and take what it publishes
    /// up to `until`.
    async fn catch_up<K: Fn() -> Timestamp, P: Bus>(
        &mut self,
        until: Timestamp,
        time: &mut TimeBase<K>,
        emulator: &mut Emulator,
        summary: &mut Summary,
        plant_link: &mut P,
    ) -> Result<(), RunError> {
        while self.behind(until) {
            tokio::select! {
                biased;
                item = plant_link.recv() => {
                    if matches!(&item, Ok(rx) if rx.timestamp <= until) {
                        self.take(item, time, emulator, summary, plant_link)?;
                    } else {
                        self.ahead = Some(item);
                    }
                }
                () = tokio::task::yield_now() => break,
            }
        }
        if self.behind(until) {
            summary.truth_behind += 1;
            if summary.truth_behind == 1 {
                tracing::warn!(
                    bus = plant_link.name(),
                    "the plant link lags behind the control bus: sampling an older state"
                );
            }
        }
        Ok(())
    }
}

/// The output of `future` if it is ready now, without waiting. Polled with the task's own
/// waker, so a cancel-safe `recv` left pending still wakes the task later.
async fn ready_now<F: Future>(future: F) -> Option<F::Output> {
    let mut future = std::pin::pin!(future);
    std::future::poll_fn(|cx| match future.as_mut().poll(cx) {
        Poll::Ready(value) => Poll::Ready(Some(value)),
        Poll::Pending => Poll::Ready(None),
    })
    .await
}

async fn send_all<C: Bus>(
    control: &mut C,
    frames: &[Frame],
    summary: &mut Summary,
) -> Result<(), RunError> {
    for frame in frames {
        match control.send(frame).await {
            Ok(()) => summary.frames_sent += 1,
            Err(e) if e.is_fatal() => {
                return Err(RunError::Bus {
                    bus: control.name().to_owned(),
                    source: e,
                });
            }
            Err(e) => {
                summary.send_failures += 1;
                tracing::warn!(bus = control.name(), frame = %frame, "not sent: {e}");
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod test {
    use bus::sim::{SimBus, SimConfig, SimPort};
    use embedded_can::{Frame as _, StandardId};
    use protocol::plant_link::{PLANT_STATE_ID, PlantState};
    use tokio::sync::oneshot;

    use super::*;

    fn classic(id: u16, data: &[u8]) -> Frame {
        Frame::new(StandardId::new(id).unwrap(), data).unwrap()
    }

    /// A drive with lazy physics: on a SYNC it publishes the 1 ms steps up to it, each stamped
    /// with its own instant, the cart at 0.05 m/s (and, as after the boot traffic, the first
    /// steps at 2 ms). The velocity it reports is 0, so an encoder sampling an older state
    /// reads an older position (no extrapolation hides it). With `skip_odd` it lets every
    /// other SYNC pass.
    async fn lazy_drive(mut control: SimPort, mut plant_link: SimPort, skip_odd: bool) {
        control.set_filters(&[Filter::standard(0x080)]).unwrap();
        let t0 = control.now();
        let mut published = 0u64;
        let mut syncs = 0u32;
        tokio::time::sleep(Duration::from_millis(2)).await;
        let mut due = 2;
        loop {
            for k in published..=due {
                let t = Duration::from_millis(k);
                let state = PlantState {
                    time_s: t.as_secs_f64(),
                    position: [0.05 * t.as_secs_f64(), 0.0],
                    ..PlantState::default()
                };
                let id = StandardId::from(PLANT_STATE_ID);
                let frame = Frame::fd(id, &state.to_bytes()).unwrap();
                if plant_link.send_at(&frame, t0 + t).await.is_err() {
                    return;
                }
            }
            published = due + 1;
            loop {
                let Ok(rx) = control.recv().await else {
                    return;
                };
                syncs += 1;
                if !(skip_odd && syncs % 2 == 1) {
                    due = rx.timestamp.saturating_since(t0).as_millis() as u64;
                    break;
                }
            }
        }
    }

    /// The cart encoder's readings at 20 SYNCs, with the drive's control port created before
    /// the encoders' (it runs first on a SYNC) or after them.
    async fn readings(drive_first: bool, skip_odd: bool) -> (Vec<i32>, Summary) {
        let control = SimBus::new(SimConfig::classic("vcan0", 1_000_000));
        let plant_link = SimBus::new(SimConfig::ideal_fd("vcan1"));
        let (drive, encoders) = if drive_first {
            let drive = control.port("drive");
            (drive, control.port("encoders"))
        } else {
            let encoders = control.port("encoders");
            (control.port("drive"), encoders)
        };
        let mut master = control.port("controller");
        let (stop, stopped) = oneshot::channel::<()>();
        let clock = control.clone();
        let task = tokio::spawn(run_with_clock(
            Config::default(),
            encoders,
            plant_link.port("encoders"),
            move || clock.now(),
            async {
                let _ = stopped.await;
            },
        ));
        tokio::spawn(lazy_drive(drive, plant_link.port("drive"), skip_odd));
        let start = Instant::now();
        master.send(&classic(0x000, &[0x01, 0x00])).await.unwrap();
        let mut counts = Vec::new();
        for k in 1..=20u64 {
            sleep_until(start + Duration::from_millis(10 * k)).await;
            master.send(&classic(0x080, &[k as u8])).await.unwrap();
            loop {
                let rx = master.recv().await.unwrap();
                if rx.frame.raw_id() == 0x182 {
                    counts.push(i32::from_le_bytes(rx.frame.data().try_into().unwrap()));
                    break;
                }
            }
        }
        let _ = stop.send(());
        let summary = task.await.unwrap().unwrap();
        control.shutdown();
        plant_link.shutdown();
        (counts, summary)
    }

    #[tokio::test(start_paused = true)]
    async fn a_sync_is_answered_with_the_state_up_to_it_whoever_runs_first() {
        let (first, summary) = readings(true, false).await;
        assert_eq!(summary.truth_behind, 0);
        // 0.05 m/s over 10 ms is 50 counts of 10 µm; the SYNC at 10·k ms reads step 10·k.
        let want: Vec<i32> = (1..=20).map(|k| 50 * k).collect();
        assert_eq!(first, want);
        // The encoders see the SYNC before the drive: they let it publish first.
        let (second, summary) = readings(false, false).await;
        assert_eq!(summary.truth_behind, 0);
        assert_eq!(second, want);
    }

    #[tokio::test(start_paused = true)]
    async fn a_plant_link_that_lags_is_counted() {
        let (counts, summary) = readings(false, true).await;
        assert_eq!(summary.truth_behind, 10, "every other SYNC");
        assert_eq!(
            counts[..4],
            [10, 100, 100, 200],
            "the older state each time"
        );
    }
}
