//! Several complete rigs on one simulated control bus: `controller sim --rigs N`.
//!
//! The control bus is classical CAN at `bus.bitrate`, or CAN FD with bit-rate switching
//! (`--fd-data-bitrate`): every node then sends its frames as FD frames, the payloads as
//! they are.
//!
//! Rig `k` is the configured rig with the catalogue of rig block `k`
//! ([`protocol::catalogue::Catalogue::rig_block`]): its own node IDs, PDO COB-IDs, heartbeats,
//! SDO channels and its own SYNC producer (its controller), so the rigs share nothing but the
//! wire. Rig 0 has the configured rig's catalogue. Every rig's SYNC grid lies on whole
//! multiples of Ts of the one virtual clock (`timing.sync_on_clock_grid`), so all rigs sample
//! at the same instants and every cycle is the bus's critical instant: all SYNCs, then all
//! TPDO1s, then the commands, each band in rig order. Each rig has its own plant link and its
//! own emulated mechanism; the encoders of rig `k` draw their noise from seed `seed + k`.
//!
//! The module owns the rigs' composition and the per-rig verdict: whether every cycle of a rig
//! met its deadline (both encoder frames and the command on the bus within the period after
//! its SYNC), and its worst latency per message class, read from the control bus's record
//! with the timing crate's cycle analysis. It never writes files.

use std::time::Duration;

use bus::Timestamp;
use bus::sim::{SimBus, SimConfig, TapRecord};
use emulator::truth::SamplingHub;
use serde::Serialize;
use timing::cycle::{CycleAnalyzer, CycleReport};
use timing::{CycleSpec, Role};
use tokio::sync::watch;
use tokio::time::Instant;

use controller::node::{self, RunOptions};
use controller::telemetry::Recorder;

use crate::summary::RunSummary;
use crate::{Emulator, SimError, emulator, finish, summarize_truth};

/// The most rigs one bus takes with the default node IDs (see `Catalogue::rig_block`).
pub const MAX_RIGS: usize = 31;

/// The shortest SDO timeout of a rig among several, ms.
pub const RIGS_SDO_TIMEOUT_MS: u32 = 1000;

/// What one rig of several did.
#[derive(Debug, Clone, Serialize)]
pub struct RigOutcome {
    /// The rig's block.
    pub rig: usize,
    /// The rig's SYNC COB-ID.
    pub sync_id: u16,
    /// Its controller's node ID.
    pub master: u8,
    /// Why its loop stopped (`StopCause::name`).
    pub stop: &'static str,
    /// Whether that stop is a fault.
    pub fault: bool,
    /// Control cycles run.
    pub cycles: u64,
    /// Cycles computed at the deadline without both encoder frames.
    pub late_cycles: u64,
    /// Figures of merit from the rig's true plant state.
    pub summary: RunSummary,
    /// The bus's side of the rig's loop.
    pub timing: RigTiming,
}

/// A rig's cycles as the control bus carried them.
#[derive(Debug, Clone, Default, Serialize)]
pub struct RigTiming {
    /// SYNCs of the rig on the bus.
    pub cycles: u64,
    /// Cycles whose encoder frames or command were missing or ended later than one period
    /// after the SYNC (the cycle cut short by the stop not counted).
    pub missed_cycles: u64,
    /// Peak-to-peak SYNC lateness on its grid, µs.
    pub sync_jitter_us: Option<f64>,
    /// Worst SYNC → end-of-frame latency of the encoder frames, µs.
    pub encoder_us: Option<f64>,
    /// Of the drive's TPDOs, µs.
    pub drive_tpdo_us: Option<f64>,
    /// Of the command, µs.
    pub command_us: Option<f64>,
}

impl RigTiming {
    /// Whether every cycle met the deadline.
    pub fn deadline_met(&self) -> bool {
        self.cycles > 0 && self.missed_cycles == 0
    }
}

/// Everything a run of several rigs produced.
#[derive(Debug)]
pub struct RigsOutcome {
    pub rigs: Vec<RigOutcome>,
    /// Every frame of the shared control bus.
    pub control_frames: Vec<TapRecord>,
    /// Name of the control bus.
    pub control_bus: String,
    /// Load of the control bus over the run.
    pub bus_load: f64,
    /// Virtual duration of the whole run.
    pub elapsed: Duration,
}

/// The configuration of rig `k` of several: the catalogue of block `k`, encoder seed
/// `seed + k`.
///
/// # Errors
/// A block outside the node-ID space, or a configuration that does not validate.
pub fn rig_config(base: &rig::Config, k: usize) -> Result<rig::Config, SimError> {
    let mut config = emulator::rig_config(base, k).map_err(|e| SimError::Node {
        node: "rigs",
        reason: e.to_string(),
    })?;
    // Every rig's controller on the one virtual clock's grid: all rigs sample at once, the
    // bus's worst case every cycle.
    config.timing.sync_on_clock_grid = true;
    // All controllers commission their nodes at once, beside the loops already running, and
    // SDO answers (COB-IDs 0x580 + node) lose arbitration to every rig's loop: with 17 rigs
    // an answer can wait longer than three tries of the default 200 ms.
    config.timing.sdo_timeout_ms = config.timing.sdo_timeout_ms.max(RIGS_SDO_TIMEOUT_MS);
    config.validate().map_err(|e| SimError::Node {
        node: "rigs",
        reason: format!("rig {k}: {e}"),
    })?;
    Ok(config)
}

/// Check that rigs `0..n` of `base` share no COB-ID.
///
/// # Errors
/// The first COB-ID two rigs would both send on (or a block that does not exist).
pub fn check_apart(base: &rig::Config, n: usize) -> Result<Vec<rig::Config>, SimError> {
    if n == 0 || n > MAX_RIGS {
        return Err(SimError::Node {
            node: "rigs",
            reason: format!("--rigs {n}: expected 1..={MAX_RIGS}"),
        });
    }
    let configs = (0..n)
        .map(|k| rig_config(base, k))
        .collect::<Result<Vec<_>, _>>()?;
    let mut owner = std::collections::HashMap::new();
    for (k, config) in configs.iter().enumerate() {
        for cob in config.catalogue.cob_ids_in_use() {
            if let Some(other) = owner.insert(cob, k).filter(|&other| other != k) {
                return Err(SimError::Node {
                    node: "rigs",
                    reason: format!("COB-ID {cob} used by rig {other} and rig {k}"),
                });
            }
        }
    }
    Ok(configs)
}

/// Run `n` rigs of `base` on one simulated control bus in virtual time, each for the
/// configured duration.
///
/// # Errors
/// As [`check_apart`], a design the configuration does not allow, a runtime failure.
pub fn run(
    base: &rig::Config,
    n: usize,
    fd_data_bitrate: Option<u32>,
) -> Result<RigsOutcome, SimError> {
    let configs = check_apart(base, n)?;
    if fd_data_bitrate == Some(0) {
        return Err(SimError::Node {
            node: "rigs",
            reason: "--fd-data-bitrate 0: expected a data-phase rate in bit/s".to_owned(),
        });
    }
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_time()
        .start_paused(true)
        .build()?;
    runtime.block_on(run_async(configs, fd_data_bitrate))
}

async fn run_async(
    configs: Vec<rig::Config>,
    fd_data_bitrate: Option<u32>,
) -> Result<RigsOutcome, SimError> {
    let base = &configs[0];
    let lookahead = Duration::from_millis(1);
    let control = SimBus::new(SimConfig {
        seed: base.scenario.seed,
        lookahead,
        tap_capacity: usize::MAX,
        fd: fd_data_bitrate.is_some(),
        fd_frames: fd_data_bitrate.is_some(),
        data_bitrate: fd_data_bitrate.unwrap_or(0),
        ..SimConfig::classic(base.bus.control.clone(), base.bus.bitrate)
    });
    let created = Instant::now();
    let mut control_tap = control.tap();
    let (stop_tx, stop_rx) = watch::channel(false);
    let stopped = |mut rx: watch::Receiver<bool>| async move {
        let _ = rx.wait_for(|s| *s).await;
    };
    let duration_s = base.scenario.duration_s.clamp(0.0, 3600.0);

    struct Running {
        plant_link: SimBus,
        plant_tap: bus::sim::SimTap,
        drive: tokio::task::JoinHandle<Result<(), String>>,
        encoders: tokio::task::JoinHandle<Result<(), String>>,
        controller: tokio::task::JoinHandle<(
            Result<node::Report, controller::master::MasterError>,
            Recorder,
        )>,
        plan: controller::plan::Plan,
    }
    let mut running = Vec::new();
    for (k, config) in configs.iter().enumerate() {
        let plan = controller::plan::plan(config)?;
        let plant_link = SimBus::new(SimConfig {
            lookahead,
            tap_capacity: usize::MAX,
            ..SimConfig::ideal_fd(config.bus.plant_link.clone())
        });
        let plant_tap = plant_link.tap();
        let hub = SamplingHub::new();
        let parts = (&control, &plant_link, &hub);
        let drive = tokio::spawn(emulator(
            Emulator::Drive,
            config.clone(),
            parts,
            &format!("drive-{k}"),
            stopped(stop_rx.clone()),
        ));
        let encoders = tokio::spawn(emulator(
            Emulator::Encoders,
            config.clone(),
            parts,
            &format!("encoders-{k}"),
            stopped(stop_rx.clone()),
        ));
        let options = RunOptions {
            duration: Some(Duration::from_secs_f64(config.scenario.duration_s)),
            ..RunOptions::default()
        };
        let controller = tokio::spawn({
            let port = control.port(format!("controller-{k}"));
            let (config, plan) = (config.clone(), plan.clone());
            let stop = stopped(stop_rx.clone());
            async move {
                let cycles = (duration_s / config.timing.sample_period_s) as usize + 64;
                let mut recorder = Recorder::Memory(Vec::with_capacity(cycles));
                let report = node::run(port, &config, plan, options, &mut recorder, stop).await;
                (report, recorder)
            }
        });
        running.push(Running {
            plant_link,
            plant_tap,
            drive,
            encoders,
            controller,
            plan,
        });
    }
    let mut reports = Vec::new();
    for r in &mut running {
        let (report, recorder) = (&mut r.controller).await.map_err(|e| SimError::Node {
            node: "controller",
            reason: e.to_string(),
        })?;
        reports.push((report?, recorder.finish()?));
    }
    let elapsed = created.elapsed();
    let _ = stop_tx.send(true);
    let mut rest = Vec::new();
    for r in running {
        finish("drive-emulator", r.drive, false).await?;
        finish("encoder-emulator", r.encoders, false).await?;
        rest.push((r.plant_link, r.plant_tap, r.plan));
    }
    let bus_load = control.stats().load();
    control.shutdown();
    let control_frames = Vec::from(control_tap.take_all());
    let epoch = SimConfig::default().epoch;
    let mut rigs = Vec::new();
    for (k, ((plant_link, mut plant_tap, plan), (report, rows))) in
        rest.into_iter().zip(reports).enumerate()
    {
        plant_link.shutdown();
        let truth: Vec<_> = plant_tap
            .take_all()
            .into_iter()
            .filter_map(|t| {
                Some((
                    t.timestamp,
                    protocol::plant_link::PlantState::from_frame(&t.frame).ok()?,
                ))
            })
            .collect();
        let summary = summarize_truth(&rows, &truth, report.boot_time, epoch, &plan);
        let catalogue = &configs[k].catalogue;
        rigs.push(RigOutcome {
            rig: k,
            sync_id: catalogue.sync.cob_id.raw(),
            master: catalogue.nodes.master.get(),
            stop: report.stop.name(),
            fault: report.stop.is_fault(),
            cycles: report.cycles,
            late_cycles: report.late_cycles,
            summary,
            timing: rig_timing(catalogue, &control_frames),
        });
    }
    Ok(RigsOutcome {
        rigs,
        control_frames,
        control_bus: base.bus.control.clone(),
        bus_load,
        elapsed,
    })
}

/// The cycles of the rig with `catalogue` in a control-bus record.
pub fn rig_timing(catalogue: &protocol::catalogue::Catalogue, frames: &[TapRecord]) -> RigTiming {
    let spec = CycleSpec::from_catalogue(catalogue);
    let period = spec.nominal_period;
    let mut cycle = CycleAnalyzer::new(spec, Some(period), 0);
    let mut last_ns = 0;
    for r in frames.iter().filter(|r| !r.corrupted) {
        let t_ns = nanos(r.timestamp);
        last_ns = last_ns.max(t_ns);
        let key = r.frame.id_word();
        if cycle.is_relevant(key) {
            cycle.frame(t_ns, key, r.frame.data());
        }
    }
    summarise_cycles(&cycle.finish(last_ns))
}

fn nanos(t: Timestamp) -> u64 {
    u64::try_from(t.since_epoch().as_nanos()).unwrap_or(u64::MAX)
}

/// The verdict and worst latencies of one rig's cycle report.
fn summarise_cycles(report: &CycleReport) -> RigTiming {
    let worst = |role: Role| {
        report
            .streams
            .iter()
            .filter(|s| s.role == role)
            .filter_map(|s| s.latency_us.map(|l| l.max))
            .reduce(f64::max)
    };
    // A cycle misses when a needed frame is absent or over the period; the stop's last cycle
    // (cut short when the controller ends) is not charged.
    let missed = report
        .streams
        .iter()
        .filter(|s| s.role != Role::DriveTpdo)
        .map(|s| s.missing.saturating_sub(1) + s.over_limit.unwrap_or(0))
        .max()
        .unwrap_or(0);
    RigTiming {
        cycles: report.syncs,
        missed_cycles: missed,
        sync_jitter_us: report.jitter_us,
        encoder_us: worst(Role::Encoder),
        drive_tpdo_us: worst(Role::DriveTpdo),
        command_us: worst(Role::Command),
    }
}
