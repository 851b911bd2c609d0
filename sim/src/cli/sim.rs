//! `controller sim`: the whole rig in one process on the simulated bus (the main job).

use std::fs;
use std::io::{self, BufWriter, Write};
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use bus::candump::CandumpWriter;

use crate::{self as sim, SimOptions};
use controller::cli::{Failure, load_config};

/// Arguments of `controller sim`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Rig configuration (TOML); defaults to the embedded document-000 configuration.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Plant: `cart` (document 000) or `rotary` (document 001).
    #[arg(long, value_parser = ["cart", "rotary"])]
    pub plant: Option<String>,
    /// Simulated seconds of balancing.
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    /// Reference step VALUE@TIME (repeatable; `none` clears the configured steps).
    #[arg(long, value_name = "V@T")]
    pub step: Vec<String>,
    /// Directory for telemetry, candump log, plots and summary.
    #[arg(long, value_name = "DIR", default_value = "out/sim")]
    pub out: PathBuf,
    /// Candump log of the control bus (default: DIR/control.log).
    #[arg(long, value_name = "FILE")]
    pub candump: Option<PathBuf>,
    /// Pace the run by the wall clock instead of virtual time.
    #[arg(long)]
    pub realtime: bool,
    /// Seed of the simulated bus and the encoder noise.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Drive mode: `csv` (cyclic synchronous velocity, 9) or `pv` (profile velocity, 3).
    #[arg(long, value_parser = ["csv", "pv"])]
    pub mode: Option<String>,
    /// Estimator: `kalman` or `fd` (finite differences).
    #[arg(long, value_parser = ["kalman", "fd"])]
    pub estimator: Option<String>,
    /// The Kalman filter predicts with the plant's nonlinear model
    /// (`controller.nonlinear_prediction`).
    #[arg(long)]
    pub nonlinear_prediction: bool,
    /// Integral action on the position (LQI).
    #[arg(long)]
    pub integral: bool,
    /// The MPC linearises the plant's nonlinear model along its predicted trajectory every
    /// cycle (`controller.mpc.relinearise`).
    #[arg(long)]
    pub relinearise: bool,
    /// Balancing law: `lqr` or `mpc` (constrained, `[controller.mpc]`).
    #[arg(long, value_parser = ["lqr", "mpc"])]
    pub law: Option<String>,
    /// Constant offset of the emulated drive's velocity demand, in m/s
    /// (sets `truth.cart.velocity_bias_m_s`).
    #[arg(long, value_name = "M_S")]
    pub bias: Option<f64>,
    /// The emulated servo's gain over the model's (sets `truth.cart.servo_gain` to
    /// `plant.cart.servo_gain` times F).
    #[arg(long, value_name = "F")]
    pub gain_factor: Option<f64>,
    /// Set a `[truth]` key of the emulated rig, KEY=VALUE as in the file below `[truth]`, e.g.
    /// `cart.servo_time_constant_s=0.025` or `cart_encoder_direction=-1` (repeatable).
    #[arg(long, value_name = "KEY=VALUE")]
    pub truth: Vec<String>,
    /// Initial pendulum angle from upright, in degrees.
    #[arg(long, value_name = "DEG")]
    pub initial_angle: Option<f64>,
    /// Kick TIME:DELTA — the pendulum's angular velocity jumps by DELTA rad/s (repeatable).
    #[arg(long, value_name = "T:DV")]
    pub kick: Vec<String>,
    /// Probability that a control-bus frame is lost.
    #[arg(long, value_name = "P")]
    pub drop: Option<f64>,
    /// Gaussian noise of both encoders, in counts (standard deviation).
    #[arg(long, value_name = "COUNTS")]
    pub noise: Option<f64>,
    /// Start hanging down and swing up before balancing (energy control).
    #[arg(long)]
    pub swing_up: bool,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
    /// Skip the plots.
    #[arg(long)]
    pub no_plots: bool,
    /// Run N complete rigs on the one control bus, rig k with the catalogue's rig block k
    /// (rig 0 is the configured rig); prints each rig's deadline verdict and worst latencies.
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub rigs: usize,
    /// With `--rigs`: run the control bus as CAN FD with bit-rate switching to this data-phase
    /// rate (bit/s; arbitration at `bus.bitrate`), every node sending its frames as FD frames.
    #[arg(long, value_name = "BPS", requires = "rigs")]
    pub fd_data_bitrate: Option<u32>,
}

fn parse_pair(s: &str, sep: char, what: &str) -> Result<(f64, f64), Failure> {
    let bad = || {
        Failure::usage(anyhow::anyhow!(
            "{what} {s:?}: expected two numbers separated by '{sep}'"
        ))
    };
    let (a, b) = s.split_once(sep).ok_or_else(bad)?;
    let a: f64 = a.trim().parse().map_err(|_| bad())?;
    let b: f64 = b.trim().parse().map_err(|_| bad())?;
    if !a.is_finite() || !b.is_finite() {
        return Err(bad());
    }
    Ok((a, b))
}

/// Apply the command-line overrides to a configuration.
///
/// # Errors
/// A malformed value (exit code 2).
pub fn apply(args: &Args, config: &mut rig::Config) -> Result<(), Failure> {
    if let Some(p) = &args.plant {
        config.plant.kind = if p == "rotary" {
            rig::PlantKind::Rotary
        } else {
            rig::PlantKind::Cart
        };
        if config.plant.kind == rig::PlantKind::Rotary
            && config.scenario.steps == rig::ScenarioConfig::default().steps
        {
            // Document 000's 0.1 m cart step means nothing to the arm: no step by default.
            config.scenario.steps.clear();
        }
    }
    if let Some(d) = args.duration {
        config.scenario.duration_s = d;
    }
    if !args.step.is_empty() {
        config.scenario.steps.clear();
        for s in &args.step {
            if s == "none" {
                continue;
            }
            let (value, at_s) = parse_pair(s, '@', "--step")?;
            config.scenario.steps.push(rig::Step { value, at_s });
        }
    }
    if let Some(seed) = args.seed {
        config.scenario.seed = seed;
        config.encoders.seed = seed;
    }
    match args.mode.as_deref() {
        Some("csv") => config.drive.mode = rig::DriveMode::CyclicSynchronousVelocity,
        Some("pv") => config.drive.mode = rig::DriveMode::ProfileVelocity,
        _ => {}
    }
    match args.estimator.as_deref() {
        Some("fd") => config.controller.estimator = rig::Estimator::FiniteDifference,
        Some("kalman") => config.controller.estimator = rig::Estimator::Kalman,
        _ => {}
    }
    config.controller.nonlinear_prediction |= args.nonlinear_prediction;
    config.controller.mpc.relinearise |= args.relinearise;
    if args.integral {
        config.controller.integral = true;
    }
    if let Some(law) = &args.law {
        config.controller.law = if law == "mpc" {
            rig::Law::Mpc
        } else {
            rig::Law::Lqr
        };
    }
    if let Some(b) = args.bias {
        config.truth.cart.velocity_bias_m_s = Some(b);
    }
    if let Some(g) = args.gain_factor {
        config.truth.cart.servo_gain = Some(config.plant.cart.servo_gain * g);
    }
    super::apply_truth(config, &args.truth)?;
    if args.swing_up {
        config.controller.swing_up = true;
        if args.initial_angle.is_none() {
            config.scenario.initial_angle_deg = 180.0;
        }
        if args.step.is_empty() {
            config.scenario.steps.clear();
        }
    }
    if let Some(a) = args.initial_angle {
        config.scenario.initial_angle_deg = a;
    }
    for k in &args.kick {
        let (at_s, delta_rad_s) = parse_pair(k, ':', "--kick")?;
        config.scenario.kicks.push(rig::Kick { at_s, delta_rad_s });
    }
    if let Some(p) = args.drop {
        config.scenario.bus_faults.drop_probability = p;
    }
    if let Some(n) = args.noise {
        config.encoders.cart_noise_counts = n;
        config.encoders.pendulum_noise_counts = n;
    }
    config.apply_plant_defaults();
    config.validate().map_err(Failure::usage)?;
    Ok(())
}

/// Run `controller sim`.
///
/// # Errors
/// Bad usage or configuration (exit code 2), a failed run (exit code 1).
pub fn run(args: Args) -> Result<ExitCode, Failure> {
    let mut config = load_config(args.config.as_deref())?;
    apply(&args, &mut config)?;
    if args.rigs != 1 {
        return run_rigs(&args, &config);
    }
    let outcome = sim::run(
        &config,
        &SimOptions {
            realtime: args.realtime,
            ..SimOptions::default()
        },
    )
    .map_err(|e| match e {
        sim::SimError::Plan(e) => Failure::usage(e),
        other => Failure::runtime(other),
    })?;

    fs::create_dir_all(&args.out)
        .with_context(|| format!("--out {}", args.out.display()))
        .map_err(Failure::runtime)?;
    let write =
        |name: &str, f: &dyn Fn(&mut dyn Write) -> io::Result<()>| -> Result<PathBuf, Failure> {
            let path = args.out.join(name);
            let file = fs::File::create(&path)
                .with_context(|| format!("{}", path.display()))
                .map_err(Failure::runtime)?;
            let mut w = BufWriter::new(file);
            f(&mut w)
                .and_then(|()| w.flush())
                .with_context(|| format!("{}", path.display()))
                .map_err(Failure::runtime)?;
            Ok(path)
        };
    let telemetry = write("telemetry.csv", &|w| {
        controller::telemetry::write_csv(w, &outcome.plan.state_names, &outcome.rows)
    })?;
    let candump_path = args
        .candump
        .clone()
        .unwrap_or_else(|| args.out.join("control.log"));
    {
        let file = fs::File::create(&candump_path)
            .with_context(|| format!("--candump {}", candump_path.display()))
            .map_err(Failure::runtime)?;
        let mut log = CandumpWriter::new(BufWriter::new(file), outcome.control_bus.clone());
        for r in outcome.control_frames.iter().filter(|r| !r.corrupted) {
            log.write_frame(r.timestamp, &r.frame).map_err(|e| {
                Failure::runtime(anyhow::anyhow!("{}: {e}", candump_path.display()))
            })?;
        }
        log.flush()
            .map_err(|e| Failure::runtime(anyhow::anyhow!("{}: {e}", candump_path.display())))?;
    }
    let mut plots = Vec::new();
    if !args.no_plots {
        for ext in ["png", "svg"] {
            let path = args.out.join(format!("response.{ext}"));
            crate::plot::response(&path, &config, &outcome)
                .map_err(|e| Failure::runtime(anyhow::anyhow!("{}: {e}", path.display())))?;
            plots.push(path);
        }
    }
    let summary_json = serde_json::json!({
        "plant": format!("{:?}", config.plant.kind).to_lowercase(),
        "stop": outcome.stop.name(),
        "stop_reason": outcome.stop.to_string(),
        "cycles": outcome.cycles,
        "late_cycles": outcome.late_cycles,
        "boot_time_s": outcome.boot_time.map(|d| d.as_secs_f64()),
        "bus_load": outcome.bus_load,
        "rx": outcome.rx,
        "gain": outcome.plan.gains.state.iter().collect::<Vec<_>>(),
        "gain_delayed_input": outcome.plan.gains.delayed_input,
        "gain_integral": outcome.plan.gains.integral,
        "summary": outcome.summary,
    });
    let mpc = outcome.mpc.clone();
    let mut summary_json = summary_json;
    if let Some(m) = &mpc {
        summary_json["mpc"] = serde_json::json!(m);
    }
    write("summary.json", &|w| writeln!(w, "{:#}", summary_json))?;
    if args.json {
        println!("{summary_json:#}");
    } else {
        println!(
            "controller sim: {} plant, {:?} mode, {} estimator",
            format!("{:?}", config.plant.kind).to_lowercase(),
            outcome.plan.mode,
            format!("{:?}", config.controller.estimator).to_lowercase()
        );
        println!(
            "gain k = {:?}{}{}",
            outcome
                .plan
                .gains
                .state
                .iter()
                .map(|v| (v * 1e4).round() / 1e4)
                .collect::<Vec<_>>(),
            outcome
                .plan
                .gains
                .delayed_input
                .map(|k| format!(", k_u = {k:.4}"))
                .unwrap_or_default(),
            outcome
                .plan
                .gains
                .integral
                .map(|k| format!(", k_i = {k:.4}"))
                .unwrap_or_default()
        );
        println!(
            "stopped: {} after {} cycles ({} computed late); boot {:.3} s; bus load {:.1} %",
            outcome.stop,
            outcome.cycles,
            outcome.late_cycles,
            outcome.boot_time.map_or(f64::NAN, |d| d.as_secs_f64()),
            outcome.bus_load * 100.0
        );
        println!("{}", outcome.summary);
        if let Some(m) = &mpc {
            println!("{m}");
        }
        println!(
            "wrote {}, {}{}",
            telemetry.display(),
            candump_path.display(),
            plots
                .iter()
                .map(|p| format!(", {}", p.display()))
                .collect::<String>()
        );
    }
    Ok(if outcome.stop.is_fault() {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

/// `controller sim --rigs N`: the rigs on one bus, the candump log of the bus, a table of the
/// rigs (or `--json`), `summary.json`. Exit 1 if any rig stopped for a fault or missed a
/// deadline.
fn run_rigs(args: &Args, config: &rig::Config) -> Result<ExitCode, Failure> {
    let outcome =
        crate::rigs::run(config, args.rigs, args.fd_data_bitrate).map_err(|e| match e {
            sim::SimError::Plan(e) => Failure::usage(e),
            e @ sim::SimError::Node { node: "rigs", .. } => Failure::usage(e),
            other => Failure::runtime(other),
        })?;
    fs::create_dir_all(&args.out)
        .with_context(|| format!("--out {}", args.out.display()))
        .map_err(Failure::runtime)?;
    let candump_path = args
        .candump
        .clone()
        .unwrap_or_else(|| args.out.join("control.log"));
    let written = (|| -> io::Result<()> {
        let file = fs::File::create(&candump_path)?;
        let mut log = CandumpWriter::new(BufWriter::new(file), outcome.control_bus.clone());
        for r in outcome.control_frames.iter().filter(|r| !r.corrupted) {
            log.write_frame(r.timestamp, &r.frame)?;
        }
        log.flush()
    })();
    written
        .with_context(|| format!("--candump {}", candump_path.display()))
        .map_err(Failure::runtime)?;
    let json = serde_json::json!({
        "rigs": outcome.rigs,
        "bus_load": outcome.bus_load,
        "bitrate": config.bus.bitrate,
        "fd_data_bitrate": args.fd_data_bitrate,
        "analysis": outcome.analysis,
        "analysis_from_idle": outcome.analysis_from_idle,
        "sample_period_s": config.timing.sample_period_s,
    });
    let summary = args.out.join("summary.json");
    fs::write(&summary, format!("{json:#}\n"))
        .with_context(|| format!("{}", summary.display()))
        .map_err(Failure::runtime)?;
    if args.json {
        println!("{json:#}");
    } else {
        println!(
            "controller sim --rigs {}: one bus at {} bit/s{}, Ts = {} ms, bus load {:.1} %",
            outcome.rigs.len(),
            config.bus.bitrate,
            args.fd_data_bitrate.map_or(String::new(), |d| format!(
                " (CAN FD, data phase {d} bit/s)"
            )),
            config.timing.sample_period_s * 1e3,
            outcome.bus_load * 100.0
        );
        println!(
            "  {:>3} {:>5} {:>6} {:>16} {:>7} {:>6} {:>8} {:>9} {:>9} {:>9} {:>9} {:>9}",
            "rig",
            "SYNC",
            "master",
            "stop",
            "cycles",
            "missed",
            "deadline",
            "SYNC jit",
            "encoder",
            "command",
            "drive",
            "max |θ|°"
        );
        let us = |v: Option<f64>| v.map_or("-".to_owned(), |v| format!("{v:.0}"));
        for r in &outcome.rigs {
            println!(
                "  {:>3} {:>5} {:>6} {:>16} {:>7} {:>6} {:>8} {:>9} {:>9} {:>9} {:>9} {:>9.3}",
                r.rig,
                format!("{:03X}", r.sync_id),
                r.master,
                r.stop,
                r.timing.cycles,
                r.timing.missed_cycles,
                if r.timing.deadline_met() {
                    "met"
                } else {
                    "MISSED"
                },
                us(r.timing.sync_jitter_us),
                us(r.timing.encoder_us),
                us(r.timing.command_us),
                us(r.timing.drive_tpdo_us),
                r.summary.max_abs_angle_deg
            );
        }
        println!(
            "  latencies: worst SYNC → end of frame in µs; wrote {}, {}",
            candump_path.display(),
            summary.display()
        );
        println!(
            "  response-time analysis, worst critical instant → end of frame per class, µs \
             (bound: the frames as sent, {}; a priori: worst-case stuffing, blocking):",
            if outcome.analysis_from_idle {
                "the bus idle at the critical instant"
            } else {
                "blocking by the longest lower-priority frame"
            }
        );
        println!(
            "  {:>10} {:>9} {:>9} {:>10} {:>9}",
            "class", "bound", "simulated", "pessimism", "a priori"
        );
        for c in &outcome.analysis {
            let verdict = match (c.predicted_us, c.simulated_us) {
                (Some(p), Some(s)) if s > p => "  FINDING: simulated above the bound",
                _ => "",
            };
            println!(
                "  {:>10} {:>9} {:>9} {:>10} {:>9}{verdict}",
                c.class.name(),
                us(c.predicted_us),
                us(c.simulated_us),
                c.pessimism()
                    .map_or("-".to_owned(), |p| format!("{:+.1} %", p * 100.0)),
                us(c.a_priori_us),
            );
        }
    }
    let failed = outcome
        .rigs
        .iter()
        .any(|r| r.fault || !r.timing.deadline_met());
    Ok(if failed {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}
