//! The `controller` program: a thin shell over the controller's subcommands (`controller::cli`)
//! and the simulated rig's (`sim::cli`).

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use controller::cli::{decode, design, load_config, probe, run, timing};
use sim::cli::{identify, sim as simulate, study};

/// CANopen controller for inverted pendulums.
#[derive(Debug, Parser)]
#[command(name = "controller", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Design a balancing controller (models, LQR/DLQR, observers) and print it.
    Design(design::Args),
    /// Run controller, drive emulator and encoder emulator on the simulated bus (the main job).
    Sim(simulate::Args),
    /// Balance the pendulum on a CAN interface (emulators on vcan0, or a real rig).
    Run(run::Args),
    /// Measure the rig's model (servo, pendulum, signs) on a CAN interface or with --sim on the
    /// simulated rig, and write the configuration with it in place.
    Identify(identify::Args),
    /// Find the CANopen nodes on a bus and compare them with the configuration.
    Probe(probe::Args),
    /// Analyse the timing of a control loop from a candump log.
    Timing(timing::Args),
    /// Say what every frame of a candump log means in CANopen terms (or only what changed).
    Decode(decode::Args),
    /// Controller studies: estimators, delay-aware gain, region of attraction.
    Study(study::Args),
    /// Print the effective configuration (defaults, or FILE with its defaults filled in).
    PrintConfig {
        /// Rig configuration (TOML).
        #[arg(long, value_name = "FILE")]
        config: Option<std::path::PathBuf>,
    },
}

fn main() -> ExitCode {
    let outcome = match Cli::parse().command {
        Command::Design(args) => design::run(args),
        Command::Sim(args) => simulate::run(args),
        Command::Run(args) => run::run(args),
        Command::Identify(args) => identify::run(args),
        Command::Probe(args) => probe::run(args),
        Command::Timing(args) => timing::run(args),
        Command::Decode(args) => decode::run(args),
        Command::Study(args) => study::run(args),
        Command::PrintConfig { config } => load_config(config.as_deref()).map(|c| {
            print!("{}", c.to_toml_string());
            ExitCode::SUCCESS
        }),
    };
    match outcome {
        Ok(code) => code,
        Err(failure) => {
            eprintln!("controller: {:#}", failure.error);
            ExitCode::from(failure.code)
        }
    }
}
