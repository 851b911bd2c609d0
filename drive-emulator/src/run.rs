//! The node loop: the only code of the drive emulator that touches tokio and the buses.

use std::fmt;
use std::future::Future;

use bus::gated::Gated;
use std::time::Duration;

use bus::{Bus, Filter, Frame, Received, Timestamp};
use protocol::cia402::State;
use protocol::id::CobId;
use protocol::plant_link::PLANT_STATE_ID;
use rig::{Config, ConfigError};
use tokio::time::{Instant, sleep_until};

use crate::node::{Counters, DriveNode, Output};
use crate::od::DriveSetup;

/// The highest physics rate the loop accepts, Hz (one step every 10 µs).
pub const MAX_PHYSICS_RATE_HZ: f64 = 100_000.0;

/// Why [`run`] stopped early.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The configuration is unusable for the drive.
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
pub struct Summary {
    /// The node's frame counters.
    pub counters: Counters,
    /// Frames sent on the control bus.
    pub frames_sent: u64,
    /// Plant states published on the plant link.
    pub plant_states_sent: u64,
    /// Control-bus frames the bus refused (transmit queue full, bus-off, link down).
    pub send_failures: u64,
    /// Plant states the plant link refused.
    pub plant_send_failures: u64,
    /// Non-fatal errors either bus reported (error frames, bus-off, link down).
    pub bus_errors: u64,
    /// Physics steps taken.
    pub physics_steps: u64,
    /// The CiA 402 state at the end.
    pub final_state: State,
}

impl fmt::Display for Counters {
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

/// Whether the node loop may advance the physics lazily on `plant_link`.
///
/// The plant link carries the true state of every published physics step (every step, or
/// every `drive.plant_state_every`-th). Stepping on a timer at the publishing rate publishes
/// each state at its own instant; stepping lazily, whenever the node
/// wakes for a frame or one of its timers, publishes the steps since the last wake-up in one
/// burst, each stamped with its own instant ([`Bus::send_at`]). Lazy stepping needs:
/// - a plant link that honours those stamps (the simulated bus; never SocketCAN, where the
///   kernel stamps a frame when it is sent);
/// - encoders that sample only when a control-bus frame arrives that the drive receives too,
///   so that it has published the state up to that frame before they sample: TPDOs on SYNC
///   (transmission types 0..=240, the catalogue default), SDO requests and NMT commands, which
///   the drive then also listens to ([`sampling_filters`]). An encoder TPDO on its own event
///   timer would sample between the drive's wake-ups, so such a catalogue keeps the timer.
pub fn lazy_physics<P: Bus>(config: &Config, plant_link: &P) -> bool {
    let sync_driven = |pdo: &protocol::catalogue::PdoSettings| {
        pdo.transmission_type <= slave::pdo::transmission::SYNC_MAX
    };
    plant_link.can_send_at()
        && sync_driven(&config.catalogue.cart_encoder_tpdo1)
        && sync_driven(&config.catalogue.pendulum_encoder_tpdo1)
}

/// The control-bus frames that make an encoder sample and that [`control_filters`] does not
/// pass: the encoders' SDO requests. With lazy physics the drive wakes for them too.
pub fn sampling_filters(config: &Config) -> Vec<Filter> {
    let nodes = &config.catalogue.nodes;
    [nodes.cart_encoder, nodes.pendulum_encoder]
        .into_iter()
        .map(|node| Filter::standard(CobId::sdo_rx(node).raw()))
        .collect()
}

/// The control-bus frames the drive listens to: NMT, SYNC, its SDO and RPDO, heartbeats.
pub fn control_filters(setup: &DriveSetup) -> Vec<Filter> {
    let c = &setup.catalogue;
    vec![
        Filter::standard(CobId::NMT.raw()),
        Filter::standard(c.sync.cob_id.raw()),
        Filter::standard(CobId::sdo_rx(c.nodes.drive).raw()),
        Filter::standard(c.drive_rpdo1_cob_id().raw()),
        // Heartbeats: the controller's, and any other a master configures over SDO.
        Filter::standard_masked(0x700, 0x780),
    ]
}

/// Run the drive until `shutdown` completes or a bus fails for good.
///
/// The node's clock is the control bus's own ([`Bus::now`]: the wall clock on SocketCAN, the
/// virtual time on the simulated bus), so receive timestamps and timers share one time base.
/// Both buses must stamp frames with that clock.
///
/// The physics steps on a timer at the publishing rate (catching up the steps in between), or
/// lazily where [`lazy_physics`] allows
/// (the simulated plant link): the trajectory and every published state, with its stamp, are
/// the same either way.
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
    serve(
        config,
        control,
        plant_link,
        None::<fn() -> Timestamp>,
        shutdown,
    )
    .await
}

/// Run the drive with `clock` giving the present time in the buses' timestamp domain (e.g.
/// `move || sim_bus.now()`), like the encoder emulator's `run_with_clock`.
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
    serve(config, control, plant_link, Some(clock), shutdown).await
}

/// Logs the first failures of a kind, then one in `EVERY`, so that a 1 kHz stream cannot flood.
const EVERY: u64 = 1000;

struct Loop<C, P> {
    control: C,
    plant_link: P,
    summary: Summary,
}

impl<C: Bus, P: Bus> Loop<C, P> {
    /// Send a node call's frames, then its plant states: stamped with their own instants
    /// (`t0` + node time) where the plant link honours stamps, sent now where it does not.
    async fn send(&mut self, out: &Output<Frame>, t0: Timestamp) -> Result<(), RunError> {
        for frame in &out.frames {
            match self.control.send(frame).await {
                Ok(()) => self.summary.frames_sent += 1,
                Err(e) if e.is_fatal() => {
                    return Err(RunError::Bus {
                        bus: self.control.name().to_owned(),
                        source: e,
                    });
                }
                Err(e) => {
                    self.summary.send_failures += 1;
                    if self.summary.send_failures % EVERY == 1 {
                        tracing::warn!(bus = self.control.name(), frame = %frame, "not sent: {e}");
                    }
                }
            }
        }
        for (at, state) in &out.plant {
            // `embedded_can::Frame::new` keeps `bus::Frame` to classic frames; the plant link
            // is CAN FD.
            let id = embedded_can::StandardId::from(PLANT_STATE_ID);
            let Some(frame) = Frame::fd(id, &state.to_bytes()) else {
                self.summary.plant_send_failures += 1;
                continue;
            };
            let sent = self.plant_link.send_at(&frame, t0 + *at).await;
            match sent {
                Ok(()) => self.summary.plant_states_sent += 1,
                Err(e) if e.is_fatal() => {
                    return Err(RunError::Bus {
                        bus: self.plant_link.name().to_owned(),
                        source: e,
                    });
                }
                Err(e) => {
                    self.summary.plant_send_failures += 1;
                    if self.summary.plant_send_failures % EVERY == 1 {
                        tracing::warn!(bus = self.plant_link.name(), "plant state not sent: {e}");
                    }
                }
            }
        }
        Ok(())
    }
}

async fn serve<C: Bus, P: Bus, K: Fn() -> Timestamp>(
    config: Config,
    control: C,
    plant_link: P,
    clock: Option<K>,
    shutdown: impl Future<Output = ()>,
) -> Result<Summary, RunError> {
    validate(&config)?;
    let setup = DriveSetup::from_config(&config);
    let mut node = DriveNode::new(&config);
    let mut io = Loop {
        control,
        plant_link,
        summary: Summary {
            counters: Counters::default(),
            frames_sent: 0,
            plant_states_sent: 0,
            send_failures: 0,
            plant_send_failures: 0,
            bus_errors: 0,
            physics_steps: 0,
            final_state: node.state(),
        },
    };
    let bus_error = |bus: &str, source| RunError::Bus {
        bus: bus.to_owned(),
        source,
    };
    let lazy = lazy_physics(&config, &io.plant_link);
    node.publish_on_every_call(lazy);
    let mut filters = control_filters(&setup);
    if lazy {
        filters.extend(sampling_filters(&config));
    }
    io.control
        .set_filters(&filters)
        .map_err(|e| bus_error(io.control.name(), e))?;
    // The drive publishes on the plant link and listens to nothing there.
    io.plant_link
        .set_filters(&[])
        .map_err(|e| bus_error(io.plant_link.name(), e))?;
    let now = |control: &C| match &clock {
        Some(clock) => clock(),
        None => control.now(),
    };
    let t0 = now(&io.control);
    let since_start = |t: Timestamp| t.saturating_since(t0);
    // Frames the drive receives only to keep the truth current for the encoders.
    let own = control_filters(&setup);
    let for_the_drive = |frame: &Frame| Filter::list_matches(Some(&own), frame);
    tracing::info!(
        control = io.control.name(),
        plant_link = io.plant_link.name(),
        node = setup.catalogue.nodes.drive.get(),
        plant = if setup.rotary { "rotary" } else { "cart" },
        mode = ?setup.mode,
        physics_rate_hz = config.drive.physics_rate_hz,
        lazy_physics = lazy,
        "drive emulator up"
    );

    // Run one node call and publish what it produced, each plant state at its step's instant.
    // One output for every call: its buffers are reused.
    let mut out = Output::<Frame>::default();
    macro_rules! call {
        ($method:ident($($arg:expr),*)) => {{
            out.clear();
            node.$method($($arg,)* &mut out);
            io.send(&out, t0).await
        }};
    }

    call!(boot(Duration::ZERO))?;
    tokio::pin!(shutdown);
    let mut shutdown = Gated::new(shutdown);
    // One timer, moved only when the deadline changes: re-arming costs more than the check.
    let timer = sleep_until(Instant::now());
    tokio::pin!(timer);
    let mut armed = None;
    loop {
        let deadline = if lazy {
            node.next_timer()
        } else {
            Some(node.next_deadline())
        };
        if deadline != armed {
            armed = deadline;
            if let Some(deadline) = deadline {
                let node_now = since_start(now(&io.control));
                timer
                    .as_mut()
                    .reset(Instant::now() + deadline.saturating_sub(node_now));
            }
        }
        enum Wake {
            Frame(Received),
            Error(bus::Error),
            Timer,
        }
        let wake = tokio::select! {
            biased;
            () = &mut shutdown => break,
            received = io.control.recv() => match received {
                Ok(rx) => Wake::Frame(rx),
                Err(e) => Wake::Error(e),
            },
            () = &mut timer, if deadline.is_some() => Wake::Timer,
        };
        match wake {
            Wake::Frame(rx) if for_the_drive(&rx.frame) => {
                call!(handle_frame(since_start(rx.timestamp), &rx.frame))?;
            }
            // An encoder is about to sample: bring the truth up to the frame.
            Wake::Frame(rx) => call!(poll(since_start(rx.timestamp)))?,
            Wake::Error(e) if e.is_fatal() => return Err(bus_error(io.control.name(), e)),
            Wake::Error(e) => {
                io.summary.bus_errors += 1;
                tracing::warn!(bus = io.control.name(), "{e}");
            }
            Wake::Timer => {
                call!(poll(since_start(now(&io.control))))?;
                // A deadline the node kept is due again at once.
                armed = None;
            }
        }
    }

    // A bus that is already gone cannot take the last words; the summary still counts.
    let _ = call!(shutdown(since_start(now(&io.control))));
    let mut summary = io.summary;
    summary.counters = node.counters();
    summary.physics_steps = node.simulator().steps();
    summary.final_state = node.state();
    tracing::info!(
        counters = %summary.counters,
        frames_sent = summary.frames_sent,
        plant_states_sent = summary.plant_states_sent,
        send_failures = summary.send_failures,
        plant_send_failures = summary.plant_send_failures,
        bus_errors = summary.bus_errors,
        physics_steps = summary.physics_steps,
        "drive emulator stopped"
    );
    Ok(summary)
}

#[cfg(test)]
mod test {
    use bus::sim::{SimBus, SimConfig};
    use embedded_can::{Frame as _, StandardId};
    use protocol::plant_link::PlantState;
    use tokio::sync::oneshot;
    use tokio::time::sleep;

    use super::*;

    fn classic(id: u16, data: &[u8]) -> Frame {
        Frame::new(StandardId::new(id).unwrap(), data).unwrap()
    }

    /// The plant link of a drive commanded like the controller does it: boot, enable in
    /// cyclic synchronous velocity, 0.1 m/s from the sixth cycle, 600 ms in all.
    async fn truth_of_a_scripted_run(config: Config) -> Vec<(Timestamp, PlantState)> {
        let control = SimBus::new(SimConfig::classic("vcan0", 1_000_000));
        let plant_link = SimBus::new(SimConfig::ideal_fd("vcan1"));
        let mut master = control.port("controller");
        let mut tap = plant_link.tap();
        let (stop, stopped) = oneshot::channel::<()>();
        let clock = control.clone();
        let drive = tokio::spawn(run_with_clock(
            config,
            control.port("drive"),
            plant_link.port("drive"),
            move || clock.now(),
            async {
                let _ = stopped.await;
            },
        ));
        let start = Instant::now();
        master.send(&classic(0x000, &[0x01, 0x00])).await.unwrap();
        for k in 1..=60u32 {
            sleep_until(start + Duration::from_millis(10 * u64::from(k))).await;
            master
                .send(&classic(0x080, &[(k % 240) as u8]))
                .await
                .unwrap();
            sleep(Duration::from_micros(300)).await;
            let controlword: u16 = match k {
                1 => 0x06,
                2 => 0x07,
                _ => 0x0F,
            };
            let target: i32 = if k > 5 { 100_000 } else { 0 };
            let mut rpdo = controlword.to_le_bytes().to_vec();
            rpdo.extend_from_slice(&target.to_le_bytes());
            master.send(&classic(0x201, &rpdo)).await.unwrap();
            if k % 10 == 1 {
                master.send(&classic(0x77F, &[0x05])).await.unwrap();
            }
        }
        let _ = stop.send(());
        let summary = drive.await.unwrap().unwrap();
        assert_eq!(summary.plant_send_failures, 0);
        assert_eq!(summary.plant_states_sent, summary.physics_steps + 1);
        let mut truth = Vec::new();
        while let Some(record) = tap.try_recv() {
            truth.push((
                record.timestamp,
                PlantState::from_frame(&record.frame).unwrap(),
            ));
        }
        truth
    }

    fn timer_driven_encoders() -> Config {
        let mut config = Config::default();
        for pdo in [
            &mut config.catalogue.cart_encoder_tpdo1,
            &mut config.catalogue.pendulum_encoder_tpdo1,
        ] {
            pdo.transmission_type = 255;
            pdo.event_timer_ms = 10;
        }
        config
    }

    #[test]
    fn lazy_physics_needs_stamps_and_encoders_that_sample_on_frames() {
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_time()
            .start_paused(true)
            .build()
            .unwrap();
        runtime.block_on(async {
            let ideal = SimBus::new(SimConfig::ideal_fd("vcan1")).port("drive");
            let timed = SimBus::new(SimConfig::classic("vcan1", 1_000_000)).port("drive");
            assert!(lazy_physics(&Config::default(), &ideal));
            assert!(!lazy_physics(&Config::default(), &timed));
            assert!(!lazy_physics(&timer_driven_encoders(), &ideal));
        });
        let filters = sampling_filters(&Config::default());
        let ids: Vec<u32> = [0x602, 0x603, 0x604, 0x080]
            .into_iter()
            .filter(|&id| Filter::list_matches(Some(&filters), &classic(id as u16, &[0])))
            .collect();
        assert_eq!(ids, [0x602, 0x603], "the encoders' SDO requests");
    }

    #[tokio::test(start_paused = true)]
    async fn lazy_physics_publishes_the_same_truth_as_the_physics_timer() {
        let lazy = truth_of_a_scripted_run(Config::default()).await;
        // Encoders on their own timer keep the drive on its 1 kHz physics timer.
        let timed = truth_of_a_scripted_run(timer_driven_encoders()).await;
        assert_eq!(lazy.len(), timed.len());
        assert_eq!(lazy, timed);
        // One state per step, each stamped with the end of its step, then the last words.
        let epoch = SimConfig::default().epoch;
        let steps = &lazy[..lazy.len() - 1];
        assert!(steps.len() >= 600, "{}", steps.len());
        for (k, (stamp, state)) in (1u64..).zip(steps) {
            assert_eq!(stamp.since_epoch(), epoch + Duration::from_millis(k));
            assert!((state.time_s - k as f64 * 1e-3).abs() < 1e-12, "{state:?}");
        }
        let moved = steps.last().unwrap().1.position[0];
        assert!(moved > 0.03 && moved < 0.06, "cart at {moved} m");
    }
}
