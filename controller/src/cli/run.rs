//! `controller run`: balance the pendulum on a real CAN interface (vcan0 with the emulators, or
//! can0 with a real drive).

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use super::{Failure, load_config};
use crate::master::DeviceFacts;
use crate::node::{self, RunOptions};
use crate::telemetry::{FileRecorder, Recorder};

/// Arguments of `controller run`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// CAN interface of the control bus (overrides `bus.control`).
    #[arg(long, value_name = "IF")]
    pub iface: Option<String>,
    /// Rig configuration (TOML); defaults to the embedded document-000 configuration.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Do everything except enabling the drive: NMT start, SYNC, sensing, estimation and the
    /// control law run; the commands that would be sent are logged.
    #[arg(long)]
    pub dry_run: bool,
    /// Telemetry CSV, one row per cycle.
    #[arg(long, value_name = "FILE")]
    pub telemetry: Option<PathBuf>,
    /// Stop cleanly after this many seconds of balancing (default: until SIGINT/SIGTERM).
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    /// Run the loop SCHED_FIFO at this priority (1..=99), with its memory locked.
    #[arg(long, value_name = "PRIO")]
    pub realtime: Option<u8>,
    /// Run as rig block K of several on one bus: the catalogue's rig block K (slaves' node IDs
    /// up by 3·K, this master's down by K, SYNC COB-ID 0x080 − K), as `controller sim --rigs`
    /// gives its rig K and the emulators' `--rigs` serve it.
    #[arg(long, value_name = "K", default_value_t = 0)]
    pub rig: u8,
    /// Pin the process to this CPU (with `--realtime`).
    #[arg(long, value_name = "N", requires = "realtime")]
    pub cpu: Option<usize>,
}

/// Run `controller run`.
///
/// # Errors
/// Bad usage or configuration (exit code 2); a boot failure or a fault stop (exit code 1).
pub fn run(args: Args) -> Result<ExitCode, Failure> {
    let mut config = load_config(args.config.as_deref())?;
    if let Some(iface) = &args.iface {
        config.bus.control = iface.clone();
    }
    config.catalogue = config
        .catalogue
        .rig_block(args.rig)
        .map_err(|e| Failure::usage(anyhow::anyhow!("--rig {}: {e}", args.rig)))?;
    config
        .validate()
        .map_err(|e| Failure::usage(anyhow::anyhow!("--rig {}: {e}", args.rig)))?;
    if let Some(d) = args.duration {
        if !(d.is_finite() && d > 0.0) {
            return Err(Failure::usage(anyhow::anyhow!(
                "--duration {d}: must be > 0 s"
            )));
        }
    }
    let plan = crate::plan::plan(&config).map_err(Failure::usage)?;
    let devices = device_facts(&config)?;
    let realtime = args
        .realtime
        .map(|priority| super::realtime::Realtime::new(priority, args.cpu))
        .transpose()
        .map_err(Failure::usage)?;
    super::init_tracing();
    // Before the runtime: the threads it starts inherit the policy, the affinity and the lock.
    if let Some(realtime) = realtime {
        let applied = realtime.apply().map_err(Failure::runtime)?;
        eprintln!("controller: real-time: {applied}");
    }
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(Failure::runtime)?;
    runtime.block_on(async move {
        let bus = open(&config.bus.control)?;
        let mut recorder = match &args.telemetry {
            Some(path) => {
                let file = std::fs::File::create(path)
                    .map_err(|e| Failure::usage(anyhow::anyhow!("--telemetry {}: {e}", path.display())))?;
                Recorder::File(FileRecorder::start(
                    std::io::BufWriter::new(file),
                    crate::telemetry::header(&plan.state_names, plan.predictive.is_some()),
                ))
            }
            None => Recorder::None,
        };
        let options = RunOptions { duration: args.duration.map(Duration::from_secs_f64), dry_run: args.dry_run, devices, identify: None };
        let outcome = node::run(bus, &config, plan, options, &mut recorder, shutdown_signal()).await;
        recorder.finish().map_err(|e| Failure::runtime(anyhow::anyhow!("telemetry: {e}")))?;
        let report = outcome.map_err(Failure::runtime)?;
        eprintln!(
            "controller: stopped: {} ({} cycles, {} computed late; {} frames received, {} unknown, {} malformed)",
            report.stop, report.cycles, report.late_cycles, report.rx.frames, report.rx.unknown, report.rx.malformed
        );
        if let Some(r) = &report.reaction {
            eprintln!("controller: {r}");
        }
        if let Some(m) = &report.mpc {
            eprintln!(
                "controller: mpc: {} cycles, {} solved, {} capped, {} failed (the LQR command in the capped and failed ones); iterations p50 {} p99 {} max {}{}",
                m.cycles, m.solved, m.capped, m.failed, m.iterations_p50, m.iterations_p99, m.iterations_max,
                m.compute.map_or(String::new(), |t| format!("; {t}"))
            );
        }
        Ok(if report.stop.is_fault() { ExitCode::from(1) } else { ExitCode::SUCCESS })
    })
}

/// Read and check every device description the configuration names, before the bus is
/// touched: each must offer what the catalogue maps into its node's PDOs; their PDO counts
/// tell commissioning which PDOs exist.
///
/// # Errors
/// An unreadable or malformed description, or one that does not offer what the catalogue
/// maps (exit code 2, naming the file and the object).
pub fn device_facts(config: &rig::Config) -> Result<DeviceFacts, Failure> {
    use crate::description::{self, Role};
    let mut facts = DeviceFacts::default();
    let roles = [Role::Drive, Role::CartEncoder, Role::PendulumEncoder];
    for (i, ((key, device), role)) in config.devices.all().into_iter().zip(roles).enumerate() {
        let Some(path) = &device.eds else { continue };
        let eds = eds::Eds::from_path(path).map_err(|e| {
            Failure::usage(anyhow::anyhow!(
                "devices.{key}.eds = {}: {e}",
                path.display()
            ))
        })?;
        description::check(&eds, &config.catalogue, role).map_err(|e| {
            Failure::usage(anyhow::anyhow!(
                "devices.{key}.eds = {}: {e}",
                path.display()
            ))
        })?;
        facts.pdo_counts[i] = description::pdo_counts(Some(&eds));
    }
    Ok(facts)
}

/// Open the control bus.
///
/// # Errors
/// The interface cannot be opened (exit code 1).
#[cfg(target_os = "linux")]
pub fn open(iface: &str) -> Result<bus::socketcan::SocketCanBus, Failure> {
    bus::socketcan::SocketCanBus::open(iface, false)
        .map_err(|e| Failure::runtime(anyhow::anyhow!("--iface {iface}: {e}")))
}

/// Open the control bus `iface`.
#[cfg(not(target_os = "linux"))]
pub fn open(iface: &str) -> Result<bus::sim::SimPort, Failure> {
    Err(Failure::usage(anyhow::anyhow!(
        "--iface {iface}: SocketCAN needs Linux"
    )))
}

/// Resolves on SIGINT or SIGTERM.
pub async fn shutdown_signal() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{SignalKind, signal};
        match (
            signal(SignalKind::interrupt()),
            signal(SignalKind::terminate()),
        ) {
            (Ok(mut int), Ok(mut term)) => {
                tokio::select! {
                    _ = int.recv() => {}
                    _ = term.recv() => {}
                }
            }
            _ => std::future::pending::<()>().await,
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
}
