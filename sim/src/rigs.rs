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
//! with the timing crate's cycle analysis; and, per message class, the timing crate's
//! response-time bound for the rigs' message set ([`message_set`]) against the worst latency
//! from the critical instant the simulation shows ([`ClassLatency`]). It never writes files.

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

/// The heartbeat period of every node of a rig among several, ms.
///
/// Every node's transmit queue is a FIFO and a heartbeat has the bus's lowest priority:
/// while any rig commissions its nodes, the SDO requests and answers follow each other without
/// a gap and a heartbeat queued meanwhile waits for all of them, holding its node's SYNC or
/// PDOs behind it (with 100 ms and the beats spread, 7 of 15 rigs stopped at start-up: drive
/// RPDO deadline, stale encoder). At one second a node's first beat comes after the rigs'
/// commissioning is over, and the period holds a cycle per rig (31 rigs, 100 cycles). A silent
/// controller is still caught within 30 ms by the drive's RPDO deadline, a silent encoder
/// within a cycle by the loop.
pub const RIGS_HEARTBEAT_PERIOD_MS: u16 = 1000;

/// The heartbeat consumer time of a rig among several, ms: three and a half periods, as the
/// single rig's 350 ms for 100 ms.
pub const RIGS_HEARTBEAT_TIMEOUT_MS: u16 = 3500;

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
    /// Per message class, the response-time analysis's bound against the simulated worst
    /// case.
    pub analysis: Vec<ClassLatency>,
    /// Whether the analysis showed the bus idle at every cycle's critical instant (its bound
    /// for the frames as sent then has no blocking).
    pub analysis_from_idle: bool,
}

/// The message classes of the rigs' loops, as the analysis and the table name them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Class {
    /// Every rig's SYNC.
    Sync,
    /// The encoders' TPDO1s.
    Encoder,
    /// The controllers' commands (drive RPDO1).
    Command,
    /// The drives' TPDO1 and TPDO2.
    DriveTpdo,
    /// Every node's heartbeat (in the analysis, not in the table: no deadline in the loop).
    Heartbeat,
}

impl Class {
    /// The classes the table reports, in its order.
    pub const REPORTED: [Class; 4] = [
        Class::Sync,
        Class::Encoder,
        Class::Command,
        Class::DriveTpdo,
    ];

    /// The name in the table.
    pub fn name(self) -> &'static str {
        match self {
            Class::Sync => "SYNC",
            Class::Encoder => "encoder",
            Class::Command => "command",
            Class::DriveTpdo => "drive TPDO",
            Class::Heartbeat => "heartbeat",
        }
    }
}

/// The worst latency of one message class from the cycle's critical instant (the SYNC grid
/// point, where every rig's controller queues its SYNC) to the end of a frame, µs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ClassLatency {
    pub class: Class,
    /// The response-time analysis's bound for the frames as sent, the largest over the rigs'
    /// messages of the class (`None`: the analysis finds no bound); see [`message_set`].
    pub predicted_us: Option<f64>,
    /// The bound for any payload of the frames' lengths: worst-case stuff bits (Davis et al.
    /// eq. 1; on CAN FD each phase's worst case) and blocking by the longest lower-priority
    /// frame.
    pub a_priori_us: Option<f64>,
    /// The largest on the simulated bus once every rig's loop runs.
    pub simulated_us: Option<f64>,
}

impl ClassLatency {
    /// The bound over the simulated worst case, less one (0.05 = 5 % pessimistic); negative
    /// when the simulation exceeds the bound.
    pub fn pessimism(&self) -> Option<f64> {
        match (self.predicted_us, self.simulated_us) {
            (Some(p), Some(s)) if s > 0.0 => Some(p / s - 1.0),
            _ => None,
        }
    }
}

/// The periodic messages of `configs`' rigs in their loops, each with its class: per rig the
/// SYNC, the drive's TPDO1 and TPDO2, the command, both encoders' TPDO1 (every SYNC period)
/// and the four heartbeats (drive, encoders, controller). All are taken as queued at the
/// cycle's critical instant with no jitter, which is what the simulated rigs do: every SYNC
/// on the one grid point, the rest queued inside the busy period those SYNCs start. On CAN FD
/// (`fd_data_bitrate`) every frame is an FD frame with BRS.
pub fn message_set(
    configs: &[rig::Config],
    fd_data_bitrate: Option<u32>,
) -> Vec<(Class, timing::rta::Message)> {
    let mut set = Vec::new();
    for config in configs {
        let c = &config.catalogue;
        let cycle_ns = u64::from(c.sync.period_us) * 1000;
        let heartbeat_ns = u64::from(c.heartbeat.period_ms) * 1_000_000;
        let message = |cob: protocol::id::CobId, len: usize, period_ns: u64| timing::rta::Message {
            priority: timing::rta::arbitration_key(u32::from(cob.raw()), false, false),
            extended: false,
            max_len: u8::try_from(len).unwrap_or(u8::MAX),
            period_ns,
            jitter_ns: 0,
            fd_data_bitrate,
            bits: None,
        };
        let sync_len = usize::from(c.sync.counter_overflow > 0);
        set.push((Class::Sync, message(c.sync.cob_id, sync_len, cycle_ns)));
        for (class, cob, pdo) in [
            (Class::DriveTpdo, c.drive_tpdo1_cob_id(), &c.drive_tpdo1),
            (Class::DriveTpdo, c.drive_tpdo2_cob_id(), &c.drive_tpdo2),
            (Class::Command, c.drive_rpdo1_cob_id(), &c.drive_rpdo1),
            (
                Class::Encoder,
                c.cart_encoder_tpdo1_cob_id(),
                &c.cart_encoder_tpdo1,
            ),
            (
                Class::Encoder,
                c.pendulum_encoder_tpdo1_cob_id(),
                &c.pendulum_encoder_tpdo1,
            ),
        ] {
            if !pdo.mapping.is_empty() {
                set.push((class, message(cob, pdo.mapping.byte_len(), cycle_ns)));
            }
        }
        let n = c.nodes;
        if heartbeat_ns > 0 {
            for node in [n.drive, n.cart_encoder, n.pendulum_encoder, n.master] {
                let cob = protocol::id::CobId::heartbeat(node);
                set.push((Class::Heartbeat, message(cob, 1, heartbeat_ns)));
            }
        }
    }
    set
}

/// The uncorrupted frames of the tap from `steady_from` on, each with its arbitration key.
fn keyed(frames: &[TapRecord], steady_from: Timestamp) -> impl Iterator<Item = (u64, &TapRecord)> {
    frames
        .iter()
        .filter(move |r| !r.corrupted && r.timestamp >= steady_from)
        .map(|r| {
            let key = timing::rta::arbitration_key(
                r.frame.raw_id(),
                r.frame.is_extended(),
                r.frame.is_remote(),
            );
            (key, r)
        })
}

/// The longest frame (exact stuff bits, on the bus at `bitrate` and a data phase at
/// `data_bitrate`) of every message of `set` in `frames` from `steady_from` on, by
/// arbitration key.
fn longest_sent(
    set: &[(Class, timing::rta::Message)],
    frames: &[TapRecord],
    steady_from: Timestamp,
    (bitrate, data_bitrate): (u32, u32),
) -> std::collections::HashMap<u64, protocol::bits::FdBits> {
    let mut longest: std::collections::HashMap<u64, protocol::bits::FdBits> = set
        .iter()
        .map(|&(_, m)| (m.priority, protocol::bits::FdBits::default()))
        .collect();
    for (key, r) in keyed(frames, steady_from) {
        if let Some(worst) = longest.get_mut(&key) {
            let bits = r.frame.bits(protocol::bits::Stuffing::Exact);
            if bits.duration(bitrate, data_bitrate) > worst.duration(bitrate, data_bitrate) {
                *worst = bits;
            }
        }
    }
    longest
}

/// Whether the bus is idle at every cycle's critical instant in the steady state: the
/// cycle's loop frames end by `loop_end_ps` after it (their bound from an idle bus), and the
/// heartbeats of the busiest cycle — queued [`HEARTBEAT_LEAD_US`] before the next critical
/// instant, behind the loop frames — end before it. Then nothing lower-priority can hold the
/// bus when the SYNCs are queued, and no heartbeat sits in a node's FIFO ahead of its loop
/// frames.
fn quiet_before_next_cycle(
    configs: &[rig::Config],
    set: &[(Class, timing::rta::Message)],
    bounds: &[timing::rta::Bound],
) -> bool {
    let Some(base) = configs.first() else {
        return false;
    };
    let cycle_us = f64::from(base.catalogue.sync.period_us);
    let loop_end_us = set
        .iter()
        .zip(bounds)
        .filter(|((class, _), _)| *class != Class::Heartbeat)
        .map(|(_, b)| b.response_us)
        .try_fold(0.0f64, |end, r| r.map(|r| end.max(r)));
    let Some(loop_end_us) = loop_end_us else {
        return false;
    };
    // Heartbeat time per phase (one entry per rig's cycle slot).
    let mut per_phase: std::collections::HashMap<Option<u16>, f64> =
        std::collections::HashMap::new();
    let mut offset = 0;
    for config in configs {
        let count = message_count(config);
        let heartbeat_us: f64 = set[offset..offset + count]
            .iter()
            .zip(&bounds[offset..offset + count])
            .filter(|((class, _), _)| *class == Class::Heartbeat)
            .map(|(_, b)| b.transmission_us)
            .sum();
        *per_phase
            .entry(config.catalogue.heartbeat.phase_ms)
            .or_insert(0.0) += heartbeat_us;
        offset += count;
    }
    // Unphased heartbeats may fall anywhere: not known to be quiet.
    if per_phase.contains_key(&None) && per_phase.values().any(|&us| us > 0.0) {
        return false;
    }
    let busiest_us = per_phase.values().copied().fold(0.0, f64::max);
    let released_us = cycle_us - HEARTBEAT_LEAD_US as f64;
    loop_end_us.max(released_us) + busiest_us <= cycle_us
}

/// How many messages [`message_set`] lists for one rig of `config`.
fn message_count(config: &rig::Config) -> usize {
    message_set(std::slice::from_ref(config), None).len()
}

/// The analysis's bounds and the simulated worst case per reported class: frames of the
/// record from `steady_from` on, their latency the time since the last critical instant
/// (the grid `origin + (j + ½)·Ts`). Returns the classes and whether the bus was shown idle
/// at the critical instants ([`quiet_before_next_cycle`]).
///
/// The bound for the frames as sent takes each message's longest frame of the record
/// (exact stuff bits of the payloads the rigs really send) and, when the cycle's traffic is
/// shown to end before the next critical instant, no blocking; the a-priori bound takes the
/// worst-case stuff bits of any payload of the frames' lengths and the longest lower-priority
/// frame as blocking. The first is the tight one for these rigs (the loop's frames as sent are
/// 10–20 % shorter than the worst case); the second holds for any data.
fn class_latencies(
    configs: &[rig::Config],
    fd_data_bitrate: Option<u32>,
    frames: &[TapRecord],
    origin: Timestamp,
    steady_from: Timestamp,
) -> (Vec<ClassLatency>, bool) {
    let base = &configs[0];
    let set = message_set(configs, fd_data_bitrate);
    let messages: Vec<_> = set.iter().map(|&(_, m)| m).collect();
    let a_priori = timing::rta::analyse(&messages, base.bus.bitrate);
    let rates = (base.bus.bitrate, fd_data_bitrate.unwrap_or(0));
    let longest = longest_sent(&set, frames, steady_from, rates);
    let as_sent: Vec<_> = messages
        .iter()
        .map(|m| timing::rta::Message {
            bits: longest.get(&m.priority).copied().filter(|b| b.total() > 0),
            ..*m
        })
        .collect();
    let from_idle =
        timing::rta::analyse_with(&as_sent, base.bus.bitrate, timing::rta::Blocking::Idle);
    let idle = quiet_before_next_cycle(configs, &set, &from_idle);
    let bounds = if idle {
        from_idle
    } else {
        timing::rta::analyse(&as_sent, base.bus.bitrate)
    };
    let class_of: std::collections::HashMap<u64, Class> =
        set.iter().map(|&(class, m)| (m.priority, class)).collect();
    let period_ns = u64::from(base.catalogue.sync.period_us) * 1000;
    let half_ns = period_ns / 2;
    let mut simulated: std::collections::HashMap<Class, f64> = std::collections::HashMap::new();
    for (key, r) in keyed(frames, steady_from) {
        let Some(&class) = class_of.get(&key) else {
            continue;
        };
        let since = nanos(r.timestamp).saturating_sub(nanos(origin));
        let latency_ns = (since + period_ns - half_ns) % period_ns.max(1);
        let us = latency_ns as f64 / 1e3;
        let worst = simulated.entry(class).or_insert(0.0);
        *worst = worst.max(us);
    }
    let worst_of = |bounds: &[timing::rta::Bound], class: Class| {
        set.iter()
            .zip(bounds)
            .filter(|((c, _), _)| *c == class)
            .map(|(_, b)| b.response_us)
            .try_fold(None::<f64>, |worst, r| {
                r.map(|r| Some(worst.map_or(r, |w| w.max(r))))
            })
            .flatten()
    };
    let classes = Class::REPORTED
        .iter()
        .map(|&class| ClassLatency {
            class,
            predicted_us: worst_of(&bounds, class),
            a_priori_us: worst_of(&a_priori, class),
            simulated_us: simulated.get(&class).copied(),
        })
        .collect();
    (classes, idle)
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
    // Heartbeats every second, each rig's in a cycle of its own (see `heartbeat_phase_ms`).
    for (period, timeout) in [
        (
            &mut config.catalogue.heartbeat.period_ms,
            &mut config.catalogue.heartbeat.timeout_ms,
        ),
        (
            &mut config.timing.heartbeat_period_ms,
            &mut config.timing.heartbeat_timeout_ms,
        ),
    ] {
        *period = RIGS_HEARTBEAT_PERIOD_MS;
        *timeout = RIGS_HEARTBEAT_TIMEOUT_MS;
    }
    config.catalogue.heartbeat.phase_ms = heartbeat_phase_ms(&config.catalogue, k);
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

/// How early before a SYNC grid point a rig's heartbeats are queued, µs: the virtual clock's
/// timers fire on whole milliseconds, so one millisecond.
const HEARTBEAT_LEAD_US: u64 = 1000;

/// The heartbeat phase of rig `k` among several, ms: the rigs take turns over the heartbeat
/// period, rig `k` in cycle `k mod (period / Ts)`, and all four nodes of a rig beat one
/// millisecond before that cycle's end (its next SYNC grid point, at (j + ½)·Ts of the clock).
///
/// Why there: each node's transmit queue is a FIFO, so a heartbeat (the bus's lowest
/// priority) queued ahead of a node's loop frames holds them until it wins arbitration. Late
/// in the cycle every node has queued its frames of the cycle (the last command of 17 rigs
/// 7.4 ms after its SYNC), so a heartbeat waits behind them, goes out once the cycle's burst
/// is over and is off the bus before the next SYNCs; and with the rigs taking turns a cycle
/// carries the heartbeats of one rig (of ⌈N / cycles⌉) instead of all 4·N at once. `None`
/// when the catalogue has no heartbeat or no SYNC period.
pub fn heartbeat_phase_ms(catalogue: &protocol::catalogue::Catalogue, k: usize) -> Option<u16> {
    let period_us = u64::from(catalogue.heartbeat.period_ms) * 1000;
    let cycle_us = u64::from(catalogue.sync.period_us);
    if period_us == 0 || cycle_us == 0 {
        return None;
    }
    let cycles = (period_us / cycle_us).max(1);
    let slot = u64::try_from(k).unwrap_or(u64::MAX) % cycles;
    let at_us = (slot * cycle_us + cycle_us / 2 + cycle_us - HEARTBEAT_LEAD_US) % period_us;
    u16::try_from(at_us / 1000).ok()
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
    // Steady state: every rig's loop has sent its first command (the commissioning SDOs of
    // the slower rigs are over), one cycle on.
    let first_command = |c: &rig::Config| {
        let cob = u32::from(c.catalogue.drive_rpdo1_cob_id().raw());
        control_frames
            .iter()
            .find(|r| r.frame.raw_id() == cob)
            .map(|r| r.timestamp)
    };
    let origin = Timestamp::new(epoch);
    let steady_from = configs
        .iter()
        .map(first_command)
        .collect::<Option<Vec<_>>>()
        .and_then(|t| t.into_iter().max())
        .map_or(Timestamp::new(Duration::MAX), |t| {
            t + Duration::from_secs_f64(base.timing.sample_period_s)
        });
    let (analysis, analysis_from_idle) = class_latencies(
        &configs,
        fd_data_bitrate,
        &control_frames,
        origin,
        steady_from,
    );
    Ok(RigsOutcome {
        analysis,
        analysis_from_idle,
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
