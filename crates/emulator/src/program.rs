//! The program around an emulator node, the same for the drive and the encoder emulator: the
//! command line (`--iface`, `--plant-link`, `--config`, `--rigs`, `print-config`), the
//! configuration with
//! the interfaces given on the command line, the two SocketCAN buses (the plant link in CAN FD
//! mode), SIGINT/SIGTERM as the node's shutdown, tracing to stderr, and the exit codes:
//! 0 success, 1 runtime failure, 2 bad usage or configuration (one line on stderr naming the
//! offending value). Separate processes: the truth travels on the plant link
//! ([`TruthSource::Link`]).

use std::future::Future;
use std::path::PathBuf;
use std::pin::Pin;
use std::process::ExitCode;

use anyhow::Context;
use bus::AnyBus;
use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};
use rig::{Config, ConfigError};

use crate::{Node, Rigs, TruthSource, serve};

/// The name and the one-line description `--help` shows.
#[derive(Debug, Clone, Copy)]
pub struct Program {
    pub name: &'static str,
    pub about: &'static str,
}

/// Completes on the first SIGINT or SIGTERM.
pub type Shutdown = Pin<Box<dyn Future<Output = ()>>>;

#[derive(Debug, Parser)]
#[command(version)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    /// Control bus interface (default: bus.control of the configuration).
    #[arg(long, global = true)]
    iface: Option<String>,
    /// Plant-link interface, CAN FD (default: bus.plant_link of the configuration).
    #[arg(long, global = true)]
    plant_link: Option<String>,
    /// Rig configuration file (TOML); the built-in default when left out.
    #[arg(long, global = true)]
    config: Option<PathBuf>,
    /// Serve the nodes of rig blocks 0..N, each on its own node IDs, COB-IDs, plant and
    /// plant-link ID (0x010 + block).
    #[arg(long, global = true, value_name = "N", default_value_t = 1)]
    rigs: usize,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Print the effective configuration as TOML.
    PrintConfig,
}

/// A failure and the exit code it maps to.
struct Failure {
    code: u8,
    error: anyhow::Error,
}

fn usage(error: anyhow::Error) -> Failure {
    Failure { code: 2, error }
}

fn runtime(error: anyhow::Error) -> Failure {
    Failure { code: 1, error }
}

/// Run the emulator program: parse the command line, load the configuration and build one
/// node per rig block from it (which validates it), then (unless `print-config`) open the
/// buses and serve the nodes on them until SIGINT or SIGTERM.
pub fn main<N: Node>(
    program: Program,
    build: impl Fn(&Config) -> Result<N, ConfigError>,
) -> ExitCode {
    let command = Cli::command().name(program.name).about(program.about);
    let cli = match Cli::from_arg_matches(&command.get_matches()) {
        Ok(cli) => cli,
        Err(e) => e.exit(),
    };
    match real_main(&cli, build) {
        Ok(()) => ExitCode::SUCCESS,
        Err(failure) => {
            eprintln!("{}: {:#}", program.name, failure.error);
            ExitCode::from(failure.code)
        }
    }
}

fn real_main<N: Node>(
    cli: &Cli,
    build: impl Fn(&Config) -> Result<N, ConfigError>,
) -> Result<(), Failure> {
    let mut config = Config::load(cli.config.as_deref()).map_err(|e| usage(e.into()))?;
    if let Some(iface) = &cli.iface {
        config.bus.control.clone_from(iface);
    }
    if let Some(iface) = &cli.plant_link {
        config.bus.plant_link.clone_from(iface);
    }
    let node = Rigs::build(&config, cli.rigs, build).map_err(|e| usage(e.into()))?;
    if let Some(Command::PrintConfig) = cli.command {
        print!("{}", config.to_toml_string());
        return Ok(());
    }
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .init();
    let tokio = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("cannot start the tokio runtime")
        .map_err(runtime)?;
    tokio.block_on(async move {
        let (control, plant_link) = open_buses(&config)?;
        let shutdown = shutdown_signal()
            .context("cannot install the SIGINT/SIGTERM handlers")
            .map_err(runtime)?;
        serve(node, control, plant_link, TruthSource::Link, shutdown)
            .await
            .map(|_| ())
            .map_err(|e| runtime(e.into()))
    })
}

/// The control bus and the plant link (CAN FD) the configuration names.
#[cfg(target_os = "linux")]
fn open_buses(config: &Config) -> Result<(AnyBus, AnyBus), Failure> {
    use bus::socketcan::SocketCanBus;

    // The bus errors name the interface and the OS error already.
    let control = SocketCanBus::open(&config.bus.control, false).map_err(|e| {
        usage(anyhow::anyhow!(
            "--iface {}: cannot open the control bus: {e}",
            config.bus.control
        ))
    })?;
    let plant_link = SocketCanBus::open(&config.bus.plant_link, true).map_err(|e| {
        usage(anyhow::anyhow!(
            "--plant-link {}: cannot open the plant link (CAN FD): {e}",
            config.bus.plant_link
        ))
    })?;
    Ok((control.into(), plant_link.into()))
}

#[cfg(not(target_os = "linux"))]
fn open_buses(_config: &Config) -> Result<(AnyBus, AnyBus), Failure> {
    Err(usage(anyhow::anyhow!(
        "SocketCAN needs Linux; use `controller sim` for the in-process simulation"
    )))
}

/// A future that completes on the first SIGINT or SIGTERM.
#[cfg(target_os = "linux")]
fn shutdown_signal() -> std::io::Result<Shutdown> {
    use tokio::signal::unix::{SignalKind, signal};

    let mut interrupt = signal(SignalKind::interrupt())?;
    let mut terminate = signal(SignalKind::terminate())?;
    Ok(Box::pin(async move {
        tokio::select! {
            _ = interrupt.recv() => tracing::info!("SIGINT: stopping"),
            _ = terminate.recv() => tracing::info!("SIGTERM: stopping"),
        }
    }))
}

#[cfg(not(target_os = "linux"))]
fn shutdown_signal() -> std::io::Result<Shutdown> {
    Ok(Box::pin(std::future::pending()))
}
