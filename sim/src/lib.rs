//! The whole pendulum rig in one process: the controller, the drive emulator and the encoder
//! emulator on the simulated CAN bus, in tokio's paused (virtual) clock, and the studies built
//! on batches of such runs.
//!
//! This crate sits above the controller and the emulators: it is the only library that links
//! them together, so neither depends on the other.
//!
//! [`run`] is `controller sim`: the three programs' nodes as tasks in one process, on two
//! simulated buses (control bus + plant link), in virtual time by default. The same node code runs here as on SocketCAN; only the transport differs. Under tokio's
//! paused clock a run is deterministic: the same configuration and seed give the same frames
//! and the same telemetry, bit for bit.

pub mod cli;
pub mod crane;
pub mod plot;
pub mod rigs;
pub mod study;
pub mod summary;

use std::time::Duration;

use bus::sim::{SimBus, SimConfig, SimFaults, TapRecord};
use bus::{Frame, Timestamp};
use emulator::truth::SamplingHub;
use emulator::{RunError, TruthSource, serve};
use protocol::plant_link::PlantState;
use tokio::sync::watch;
use tokio::time::Instant;

use crate::summary::{RunSummary, Sample, summarize};
use controller::control::supervisor::StopCause;
use controller::master::{MasterError, RxCounters};
use controller::node::{self, RunOptions};
use controller::plan::{Plan, PlanError};
use controller::telemetry::{Phase, Recorder, Row};

/// Options of a simulated run beyond the configuration.
#[derive(Debug, Clone, Default)]
pub struct SimOptions {
    /// Pace the run by the wall clock instead of virtual time.
    pub realtime: bool,
    /// Ask the controller to stop (as SIGINT would) this long after the start.
    pub interrupt_at: Option<Duration>,
    /// Make an emulator vanish (as `kill -9` would) this long after the start.
    pub kill: Vec<(Emulator, Duration)>,
    /// Start a fresh emulator (a new process: power-on state, boot-up message) this long after
    /// the start; pair it with an earlier `kill` of the same one.
    pub restart: Vec<(Emulator, Duration)>,
    /// Run the controller as `controller run --dry-run`: never enable the drive.
    pub dry_run: bool,
    /// Run this identification experiment instead of balancing; the run lasts as long as
    /// the experiment does.
    pub identify: Option<controller::identify::experiment::ExperimentSpec>,
}

/// One of the emulator processes of the rig.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Emulator {
    Drive,
    Encoders,
}

/// Everything a simulated run produced.
#[derive(Debug)]
pub struct SimOutcome {
    /// The plan the controller ran.
    pub plan: Plan,
    /// Why the loop stopped.
    pub stop: StopCause,
    /// Control cycles run.
    pub cycles: u64,
    /// Cycles computed at the deadline without both encoder frames.
    pub late_cycles: u64,
    /// The controller's receive counters.
    pub rx: RxCounters,
    /// Time from start to the drive in operation enabled (virtual).
    pub boot_time: Option<Duration>,
    /// Telemetry, one row per cycle.
    pub rows: Vec<Row>,
    /// How the predictive law solved, as the controller counted it (None: not predictive).
    pub mpc: Option<controller::telemetry::MpcCounts>,
    /// The controller's reaction to the frames that completed cycles, on the virtual clock (no
    /// time passes while a program computes there: the counts, not the times, are the news).
    pub reaction: Option<Box<controller::telemetry::ReactionTimes>>,
    /// Every frame of the control bus, with its end-of-frame time.
    pub control_frames: Vec<TapRecord>,
    /// The true plant state at every published physics step, with its time.
    pub truth: Vec<(Timestamp, PlantState)>,
    /// Figures of merit from the true states at the controller's samples.
    pub summary: RunSummary,
    /// Name of the control bus (for the candump log).
    pub control_bus: String,
    /// Load of the control bus over the run (fraction of bus time busy).
    pub bus_load: f64,
    /// Virtual duration of the whole run.
    pub elapsed: Duration,
    /// The identification experiment's record (empty when the run balanced).
    pub experiment: Vec<controller::identify::experiment::Row>,
}

/// A simulation that could not run.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("{0}")]
    Plan(#[from] PlanError),
    #[error("controller: {0}")]
    Master(#[from] MasterError),
    #[error("runtime: {0}")]
    Runtime(#[from] std::io::Error),
    #[error("{node}: {reason}")]
    Node { node: &'static str, reason: String },
}

/// Run the configured scenario to its end and collect what it produced.
///
/// # Errors
/// A configuration the design rejects, or a boot failure of the simulated rig.
pub fn run(config: &rig::Config, options: &SimOptions) -> Result<SimOutcome, SimError> {
    let plan = controller::plan::plan(config)?;
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_time()
        .start_paused(!options.realtime)
        .build()?;
    // Boxed: the runtime moves the future's `Poll` output at every poll, pending or not.
    let outcome = runtime.block_on(async { run_async(config, plan, options).await.map(Box::new) });
    outcome.map(|outcome| *outcome)
}

/// The simulated run inside a tokio runtime (paused or not, as the caller chose).
///
/// # Errors
/// As [`run`].
pub async fn run_async(
    config: &rig::Config,
    plan: Plan,
    options: &SimOptions,
) -> Result<SimOutcome, SimError> {
    let lookahead = if options.realtime {
        Duration::ZERO
    } else {
        Duration::from_millis(1)
    };
    let faults = &config.scenario.bus_faults;
    let control = SimBus::new(SimConfig {
        seed: config.scenario.seed,
        faults: SimFaults {
            drop_probability: faults.drop_probability,
            corrupt_probability: faults.corrupt_probability,
            bus_off: faults.bus_off.map(|b| {
                (
                    Duration::from_secs_f64(b.at_s),
                    Duration::from_secs_f64(b.duration_s),
                )
            }),
            ..SimFaults::default()
        },
        lookahead,
        // The run's recording: kept whole, read once the run is over.
        tap_capacity: usize::MAX,
        ..SimConfig::classic(config.bus.control.clone(), config.bus.bitrate)
    });
    let plant_link = SimBus::new(SimConfig {
        lookahead,
        tap_capacity: usize::MAX,
        ..SimConfig::ideal_fd(config.bus.plant_link.clone())
    });
    let created = Instant::now();
    let mut control_tap = control.tap();
    let mut plant_tap = plant_link.tap();
    // Room for the whole recording as the default catalogue fills it: a SYNC, four TPDOs and
    // a command per cycle, heartbeats; a plant state per published physics step.
    let duration_s = config.scenario.duration_s.clamp(0.0, 3600.0);
    control_tap.reserve((duration_s / config.timing.sample_period_s * 8.0) as usize + 256);
    plant_tap.reserve(
        (duration_s * config.drive.physics_rate_hz
            / f64::from(config.drive.plant_state_every.max(1))) as usize
            + 256,
    );

    let (stop_tx, stop_rx) = watch::channel(false);
    let stopped = |mut rx: watch::Receiver<bool>| async move {
        let _ = rx.wait_for(|s| *s).await;
    };
    // The encoders sample the drive's plant through the hub, not through the plant link.
    let hub = SamplingHub::new();
    let rig = (&control, &plant_link, &hub);
    let drive = tokio::spawn(emulator(
        Emulator::Drive,
        config.clone(),
        rig,
        "drive",
        stopped(stop_rx.clone()),
    ));
    let encoders = tokio::spawn(emulator(
        Emulator::Encoders,
        config.clone(),
        rig,
        "encoders",
        stopped(stop_rx.clone()),
    ));
    for &(who, at) in &options.kill {
        let handle = match who {
            Emulator::Drive => drive.abort_handle(),
            Emulator::Encoders => encoders.abort_handle(),
        };
        tokio::spawn(async move {
            tokio::time::sleep_until(created + at).await;
            handle.abort();
        });
    }
    let restarts: Vec<_> = options
        .restart
        .iter()
        .enumerate()
        .map(|(i, &(who, at))| {
            let (config, stop) = (config.clone(), stopped(stop_rx.clone()));
            let ended = stopped(stop_rx.clone());
            let (control, plant_link, hub) = (control.clone(), plant_link.clone(), hub.clone());
            let base = match who {
                Emulator::Drive => "drive",
                Emulator::Encoders => "encoders",
            };
            let name = format!("{base}#{}", i + 2);
            tokio::spawn(async move {
                tokio::select! {
                    () = tokio::time::sleep_until(created + at) => {}
                    // The run ended before the restart was due.
                    () = ended => return Ok(()),
                }
                emulator(who, config, (&control, &plant_link, &hub), &name, stop).await
            })
        })
        .collect();

    let run_options = RunOptions {
        duration: match options.identify {
            Some(_) => None,
            None => Some(Duration::from_secs_f64(config.scenario.duration_s)),
        },
        dry_run: options.dry_run,
        identify: options.identify,
        ..RunOptions::default()
    };
    // A task like the emulators, not the future the runtime blocks on: the runtime polls that
    // one only between batches of tasks, so the simulated bus would wait for it with a whole
    // runtime turn after every frame it receives.
    let controller = tokio::spawn({
        let (port, config, plan) = (control.port("controller"), config.clone(), plan.clone());
        let stop = stopped(stop_rx.clone());
        async move {
            let cycles = (duration_s / config.timing.sample_period_s) as usize + 64;
            let mut recorder = Recorder::Memory(Vec::with_capacity(cycles));
            let report = node::run(port, &config, plan, run_options, &mut recorder, stop).await;
            (report, recorder)
        }
    });
    let (report, recorder) = controller.await.map_err(|e| SimError::Node {
        node: "controller",
        reason: e.to_string(),
    })?;
    let elapsed = created.elapsed();
    // Let the emulators see the last commands, then end them.
    let _ = stop_tx.send(true);
    let killed = |who| options.kill.iter().any(|(w, _)| *w == who);
    finish("drive-emulator", drive, killed(Emulator::Drive)).await?;
    finish("encoder-emulator", encoders, killed(Emulator::Encoders)).await?;
    for task in restarts {
        finish("restarted emulator", task, false).await?;
    }
    let bus_load = control.stats().load();
    control.shutdown();
    plant_link.shutdown();
    let control_frames = Vec::from(control_tap.take_all());
    let truth: Vec<_> = plant_tap
        .take_all()
        .into_iter()
        .filter_map(|r| Some((r.timestamp, PlantState::from_frame(&r.frame).ok()?)))
        .collect();
    let report = report?;
    let rows = recorder.finish()?;
    let epoch = SimConfig::default().epoch;
    let summary = summarize_truth(
        &rows,
        &truth,
        // The controller starts with the rig: its loop time 0 is as far from `created`.
        report.boot_time,
        epoch,
        &plan,
    );
    Ok(SimOutcome {
        plan,
        stop: report.stop,
        cycles: report.cycles,
        late_cycles: report.late_cycles,
        mpc: report.mpc.clone(),
        reaction: report.reaction.clone(),
        rx: report.rx,
        boot_time: report.boot_time,
        rows,
        control_frames,
        truth,
        summary,
        control_bus: config.bus.control.clone(),
        bus_load,
        elapsed,
        experiment: report.experiment,
    })
}

/// An emulator process on ports called `name` of the two buses, until `stop`. The drive
/// attaches to the hub as a freshly powered-on plant (a restart replaces the plant the
/// encoders sample); the encoders sample through the hub.
pub(crate) fn emulator(
    who: Emulator,
    config: rig::Config,
    (control, plant_link, hub): (&SimBus, &SimBus, &SamplingHub),
    name: &str,
    stop: impl Future<Output = ()> + Send + 'static,
) -> impl Future<Output = Result<(), String>> + Send + 'static {
    let (control_port, plant_port) = (control.port(name), plant_link.port(name));
    let truth = match who {
        Emulator::Drive => TruthSource::Serve(hub.serve()),
        Emulator::Encoders => TruthSource::Sample(hub.sampler()),
    };
    async move {
        let served = match who {
            Emulator::Drive => match drive_emulator::node(&config) {
                Ok(node) => serve(node, control_port, plant_port, truth, stop)
                    .await
                    .map(|_| ()),
                Err(e) => Err(e.into()),
            },
            Emulator::Encoders => match encoder_emulator::node(&config) {
                Ok(node) => serve(node, control_port, plant_port, truth, stop)
                    .await
                    .map(|_| ()),
                Err(e) => Err(e.into()),
            },
        };
        served.map_err(|e: RunError| e.to_string())
    }
}

/// Wait (1 s at most) for an emulator task to end after the stop signal.
pub(crate) async fn finish<T, E: std::fmt::Display>(
    node: &'static str,
    task: tokio::task::JoinHandle<Result<T, E>>,
    killed: bool,
) -> Result<Option<T>, SimError> {
    let fail = |reason: String| Err(SimError::Node { node, reason });
    match tokio::time::timeout(Duration::from_secs(1), task).await {
        Ok(Ok(Ok(summary))) => Ok(Some(summary)),
        Ok(Err(e)) if killed && e.is_cancelled() => Ok(None),
        Ok(Ok(Err(e))) => fail(e.to_string()),
        Ok(Err(e)) => fail(e.to_string()),
        Err(_) => fail("did not stop within 1 s".into()),
    }
}

/// The figures of merit from the true plant state at each balancing cycle.
pub(crate) fn summarize_truth(
    rows: &[Row],
    truth: &[(Timestamp, PlantState)],
    t0: Option<Duration>,
    epoch: Duration,
    plan: &Plan,
) -> RunSummary {
    let samples: Vec<Sample> = rows
        .iter()
        .filter(|r| matches!(r.phase, Phase::Balancing | Phase::SwingUp))
        .map(|r| {
            let (position, angle) = match t0 {
                Some(t0) => {
                    let at = epoch + t0 + Duration::from_secs_f64(r.time_s.max(0.0));
                    let i = truth.partition_point(|(ts, _)| ts.since_epoch() <= at);
                    match i.checked_sub(1).and_then(|i| truth.get(i)) {
                        Some((_, s)) => (
                            s.position[0],
                            controller::control::swing_up::wrap_angle(s.position[1]),
                        ),
                        None => (
                            r.estimate[plan.position_index],
                            r.estimate[plan.angle_index],
                        ),
                    }
                }
                None => (
                    r.estimate[plan.position_index],
                    r.estimate[plan.angle_index],
                ),
            };
            Sample {
                t: r.time_s,
                position,
                angle,
                reference: r.reference,
                u: r.u,
                saturated: r.saturated,
            }
        })
        .collect();
    summarize(&samples, plan.sample_period_s)
}

/// Decode the command frames of a control-bus record: (time, controlword, target) per RPDO.
pub fn commands(config: &rig::Config, frames: &[TapRecord]) -> Vec<(Timestamp, u16, i32)> {
    frames
        .iter()
        .filter(|r| !r.corrupted)
        .filter_map(|r| match config.catalogue.classify::<Frame>(&r.frame) {
            protocol::catalogue::Message::DriveCommand {
                controlword,
                target,
            } => Some((r.timestamp, controlword.0, target)),
            _ => None,
        })
        .collect()
}
