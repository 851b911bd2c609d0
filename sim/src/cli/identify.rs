//! `controller identify`: on a CAN interface (`controller::cli::identify`), or with `--sim` on
//! the simulated rig in virtual time, the pendulum hanging at rest. Both write the same
//! output directory from the experiment's record.

use std::process::ExitCode;

use crate::{self as sim, SimOptions};
use controller::cli::identify as bus_identify;
use controller::cli::{Failure, load_config};
use controller::identify::outcome;

/// Arguments of `controller identify`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub bus: bus_identify::Args,
    /// Identify the simulated rig (drive and encoder emulators, virtual time) instead of a
    /// CAN interface.
    #[arg(long, conflicts_with = "iface")]
    pub sim: bool,
    /// With --sim: set a `[truth]` key of the emulated rig, KEY=VALUE as in the file below
    /// `[truth]`, e.g. `cart.servo_gain=0.8` (repeatable).
    #[arg(long, value_name = "KEY=VALUE", requires = "sim")]
    pub truth: Vec<String>,
    /// With --sim: Gaussian noise of both encoders, in counts (standard deviation).
    #[arg(long, value_name = "COUNTS", requires = "sim")]
    pub noise: Option<f64>,
}

/// Run `controller identify`.
///
/// # Errors
/// Bad usage or configuration (exit code 2); a boot failure, a fault stop or a record that
/// cannot be analysed (exit code 1).
pub fn run(args: Args) -> Result<ExitCode, Failure> {
    if !args.sim {
        return bus_identify::run(args.bus);
    }
    let mut config = load_config(args.bus.config.as_deref())?;
    bus_identify::apply_plant(&args.bus, &mut config)?;
    super::apply_truth(&mut config, &args.truth)?;
    if let Some(n) = args.noise {
        config.encoders.cart_noise_counts = n;
        config.encoders.pendulum_noise_counts = n;
    }
    config.validate().map_err(Failure::usage)?;
    let hanging = outcome::experiment_config(&config);
    let run = sim::run(
        &hanging,
        &SimOptions {
            identify: Some(outcome::experiment_spec(&config)),
            ..SimOptions::default()
        },
    )
    .map_err(|e| match e {
        sim::SimError::Plan(e) => Failure::usage(e),
        other => Failure::runtime(other),
    })?;
    bus_identify::write_outcome(&config, &run.stop, &run.experiment, &args.bus.out)
}
