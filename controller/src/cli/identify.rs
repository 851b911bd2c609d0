//! `controller identify`: measure the rig's model over the bus the loop will use — the servo's
//! time constant, gain, bias and dead time, the pendulum's length and friction, the sensors'
//! signs; for the rotary arm its motor's constants, its damping and its pendulum's frequency
//! and inertia — and write the configuration with them in place.
//!
//! This module runs the experiment on a real interface and turns any record (from here or from
//! the simulated rig) into the output directory: `identified.toml`, `report.json`, the fits
//! over their data (`servo.{png,svg}`, `swing.{png,svg}`) and a summary on stdout. It never
//! links an emulator; the simulated rig's `controller identify --sim` calls [`write_outcome`].

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;

use super::{Failure, load_config};
use crate::control::supervisor::StopCause;
use crate::identify::analysis::{self, Identified, analyse};
use crate::identify::experiment::{Row, Stage};
use crate::identify::fit::{self, ServoRecord};
use crate::identify::outcome::{self, Conclusion, DIFFERS_SIGMAS};
use crate::node::{self, RunOptions};
use crate::plot::{Panel, Series, Style, render};
use crate::telemetry::Recorder;

/// Arguments of `controller identify` on a CAN interface.
#[derive(Debug, Clone, clap::Args)]
#[group(skip)]
pub struct Args {
    /// CAN interface of the control bus (overrides `bus.control`).
    #[arg(long, value_name = "IF")]
    pub iface: Option<String>,
    /// Rig configuration (TOML); defaults to the embedded document-000 configuration.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// The plant (overrides `plant.kind`): document 000's cart or document 001's rotary arm.
    #[arg(long, value_parser = ["cart", "rotary"])]
    pub plant: Option<String>,
    /// Directory for identified.toml, report.json and the plots.
    #[arg(long, value_name = "DIR", default_value = "out/identify")]
    pub out: PathBuf,
}

/// Run `controller identify` on a CAN interface.
///
/// # Errors
/// Bad usage or configuration (exit code 2); a boot failure, a fault stop or a record that
/// cannot be analysed (exit code 1).
pub fn run(args: Args) -> Result<ExitCode, Failure> {
    let mut config = load_config(args.config.as_deref())?;
    apply_plant(&args, &mut config)?;
    if let Some(iface) = &args.iface {
        config.bus.control = iface.clone();
    }
    let hanging = outcome::experiment_config(&config);
    let plan = crate::plan::plan(&hanging).map_err(Failure::usage)?;
    let options = RunOptions {
        identify: Some(outcome::experiment_spec(&config)),
        ..RunOptions::default()
    };
    super::init_tracing();
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(Failure::runtime)?;
    let report = runtime.block_on(async {
        let bus = super::run::open(&hanging.bus.control)?;
        let mut recorder = Recorder::None;
        node::run(
            bus,
            &hanging,
            plan,
            options,
            &mut recorder,
            super::run::shutdown_signal(),
        )
        .await
        .map_err(Failure::runtime)
    })?;
    write_outcome(&config, &report.stop, &report.experiment, &args.out)
}

/// Put `--plant` into `config`, with the plant's defaults (the rotary arm's voltage drive).
///
/// # Errors
/// The configuration that results is not valid (exit code 2).
pub fn apply_plant(args: &Args, config: &mut rig::Config) -> Result<(), Failure> {
    if let Some(plant) = &args.plant {
        config.plant.kind = if plant == "rotary" {
            rig::PlantKind::Rotary
        } else {
            rig::PlantKind::Cart
        };
        config.apply_plant_defaults();
        config.validate().map_err(Failure::usage)?;
    }
    Ok(())
}

/// Analyse the record of an experiment that ran from `config` and stopped for `stop`; write
/// the output directory `out` and print the summary.
///
/// # Errors
/// A fault stop, a record that cannot be analysed, a file that cannot be written (exit
/// code 1), each in one line naming what was missing.
pub fn write_outcome(
    config: &rig::Config,
    stop: &StopCause,
    rows: &[Row],
    out: &Path,
) -> Result<ExitCode, Failure> {
    if *stop != StopCause::ExperimentDone {
        return Err(Failure::runtime(anyhow::anyhow!(
            "identify: stopped ({stop}) after {} cycles of the experiment; nothing identified",
            rows.len()
        )));
    }
    let ts = config.timing.sample_period_s;
    let spec = outcome::experiment_spec(config);
    let id = analyse(rows, &spec, &outcome::mechanism(config))
        .map_err(|e| Failure::runtime(anyhow::anyhow!("identify: {e}")))?;
    let conclusion = outcome::conclude(config, &id);
    std::fs::create_dir_all(out)
        .with_context(|| format!("--out {}", out.display()))
        .map_err(Failure::runtime)?;
    let write = |name: &str, text: &str| -> Result<PathBuf, Failure> {
        let path = out.join(name);
        std::fs::write(&path, text)
            .with_context(|| path.display().to_string())
            .map_err(Failure::runtime)?;
        Ok(path)
    };
    let toml_path = write(
        "identified.toml",
        &format!(
            "# The configuration `controller identify` ran with, the identified values in place.\n{}",
            conclusion.config.to_toml_string()
        ),
    )?;
    let report = serde_json::json!({
        "plant": format!("{:?}", config.plant.kind).to_lowercase(),
        "sample_period_s": ts,
        "record": {
            "cycles": rows.len(),
            "seconds": rows.len() as f64 * ts,
            "servo_samples": id.servo.samples,
            "swing_samples": id.swing.samples,
        },
        "identified": id,
        "residuals": {
            "servo_position_rms": id.servo.residual_rms,
            "swing_angle_rms_rad": id.swing.residual_rms,
        },
        "findings": conclusion.findings,
        "differs": conclusion.findings.iter().filter(|f| f.differs).map(|f| f.key.clone()).collect::<Vec<_>>(),
        "differs_sigmas": DIFFERS_SIGMAS,
        "notes": conclusion.notes,
    });
    let report_path = write("report.json", &format!("{report:#}\n"))?;
    let mut plots = Vec::new();
    for ext in ["png", "svg"] {
        for (name, panels) in [
            ("servo", servo_panels(config, rows, &id)),
            ("swing", vec![swing_panel(rows, &id, ts)]),
        ] {
            let path = out.join(format!("{name}.{ext}"));
            render(&path, (1000, 360 * panels.len() as u32), &panels)
                .map_err(|e| Failure::runtime(anyhow::anyhow!("{}: {e}", path.display())))?;
            plots.push(path);
        }
    }
    let mut stdout = std::io::stdout().lock();
    let _ = summary(&mut stdout, config, &id, &conclusion);
    let _ = writeln!(
        stdout,
        "wrote {}, {}{}",
        toml_path.display(),
        report_path.display(),
        plots
            .iter()
            .map(|p| format!(", {}", p.display()))
            .collect::<String>()
    );
    Ok(ExitCode::SUCCESS)
}

/// The one-screen summary: each value beside the configured one, `*` where they differ.
fn summary(
    w: &mut dyn Write,
    config: &rig::Config,
    id: &Identified,
    c: &Conclusion,
) -> std::io::Result<()> {
    writeln!(
        w,
        "controller identify: {} plant, {} s servo record, {} s free swing",
        format!("{:?}", config.plant.kind).to_lowercase(),
        id.servo.samples as f64 * config.timing.sample_period_s,
        id.swing.samples as f64 * config.timing.sample_period_s,
    )?;
    writeln!(
        w,
        "  {:<36} {:>12} {:>26}",
        "", "configured", "identified ± 1σ"
    )?;
    for f in &c.findings {
        let configured = f.configured.map_or("-".to_owned(), number);
        let identified = format!(
            "{} ± {}",
            number(f.identified.value),
            number(f.identified.sigma)
        );
        writeln!(
            w,
            "{} {:<36} {:>12} {:>26} {}{}",
            if f.differs { "*" } else { " " },
            f.key,
            configured,
            identified,
            f.unit,
            if f.written { "" } else { "  (reported only)" }
        )?;
    }
    writeln!(
        w,
        "  * differs from the configuration by more than {DIFFERS_SIGMAS}σ; servo residual {:.2e}, swing residual {:.2e} rad",
        id.servo.residual_rms, id.swing.residual_rms
    )?;
    for note in &c.notes {
        writeln!(w, "  note: {note}")?;
    }
    Ok(())
}

/// Five decimals, or five significant digits for the small constants of the rotary motor.
fn number(v: f64) -> String {
    if v == 0.0 || v.abs() >= 0.01 {
        format!("{v:.5}")
    } else {
        format!("{v:.4e}")
    }
}

fn stage_rows(rows: &[Row], stage: Stage) -> Vec<(usize, &Row)> {
    rows.iter()
        .enumerate()
        .filter(|(_, r)| r.stage == stage)
        .collect()
}

/// The measured position over the servo stage and the fitted servo driven by the same
/// commands; the commands below.
fn servo_panels(config: &rig::Config, rows: &[Row], id: &Identified) -> Vec<Panel> {
    let ts = config.timing.sample_period_s;
    let servo = stage_rows(rows, Stage::Servo);
    let command: Vec<f64> = servo.iter().map(|(_, r)| r.command).collect();
    let position: Vec<f64> = servo.iter().map(|(_, r)| r.position).collect();
    let angle: Vec<f64> = servo.iter().map(|(_, r)| r.angle).collect();
    let times: Vec<f64> = servo.iter().map(|(_, r)| r.time_s).collect();
    // The rows the analysis trusted, so that the fit drawn is the fit reported.
    let all_trusted = analysis::trusted(rows);
    let trusted: Vec<bool> = servo.iter().map(|&(i, _)| all_trusted[i]).collect();
    let record = ServoRecord {
        sample_period_s: ts,
        times_s: Some(&times),
        max_time_constant_s: outcome::experiment_spec(config).max_time_constant_s(),
        command: &command,
        position: &position,
        reaction: id.rotary.map(|_| angle.as_slice()),
        trusted: Some(&trusted),
    };
    // The fit again: its initial state, and its prediction in the sensor's own sign.
    let predicted = fit::fit_servo(&record)
        .map(|(fit, initial)| fit.predict(&record, initial))
        .unwrap_or_default();
    let time = |i: usize| i as f64 * ts;
    let unit = if config.plant.kind == rig::PlantKind::Rotary {
        "rad"
    } else {
        "m"
    };
    let mut position_panel = Panel::new(
        format!(
            "servo: T = {:.4} s, K = {:.4}, bias {:.4}, dead time {:.4} s",
            id.servo.time_constant_s.value,
            id.servo.gain.value,
            id.servo.bias.value,
            id.servo.dead_time_s.value
        ),
        "t [s]",
        format!("position as counted [{unit}]"),
    );
    position_panel.series = vec![
        Series {
            label: "measured".into(),
            points: servo.iter().map(|(i, r)| (time(*i), r.position)).collect(),
            style: Style::Points,
        },
        Series {
            label: "fitted model".into(),
            points: servo
                .iter()
                .zip(&predicted)
                .map(|((i, _), p)| (time(*i), *p))
                .collect(),
            style: Style::Line,
        },
    ];
    let mut command_panel = Panel::new("command", "t [s]", "u");
    command_panel.series = vec![Series {
        label: "command".into(),
        points: servo.iter().map(|(i, r)| (time(*i), r.command)).collect(),
        style: Style::Line,
    }];
    vec![position_panel, command_panel]
}

/// The measured angle over the free swing and the fitted damped swing.
fn swing_panel(rows: &[Row], id: &Identified, ts: f64) -> Panel {
    let swing = stage_rows(rows, Stage::Swing);
    let s = &id.swing;
    let w = std::f64::consts::TAU * s.damped_frequency_hz.value;
    let decay = s.decay_per_s.value;
    // The fit's amplitudes are linear: solve them again on its frequency, decay and centre.
    let basis = |k: usize| {
        let t = k as f64 * ts;
        let e = (-decay * t).exp();
        (e * (w * t).cos(), e * (w * t).sin())
    };
    let (mut aa, mut ab, mut bb, mut ay, mut by) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (k, (_, r)) in swing.iter().enumerate() {
        let (a, b) = basis(k);
        let y = r.angle - s.centre_rad;
        aa += a * a;
        ab += a * b;
        bb += b * b;
        ay += a * y;
        by += b * y;
    }
    let det = aa * bb - ab * ab;
    let (ca, cb) = if det.abs() > 0.0 {
        ((ay * bb - by * ab) / det, (by * aa - ay * ab) / det)
    } else {
        (0.0, 0.0)
    };
    let title = match &id.rotary {
        Some(r) => format!(
            "free swing of pendulum and arm: {:.4} Hz, decay {:.4} 1/s; arm held {:.4} Hz",
            s.natural_frequency_hz.value, decay, r.held_swing_hz.value
        ),
        None => format!(
            "free swing: natural frequency {:.4} Hz, decay {:.4} 1/s, length {:.4} m",
            s.natural_frequency_hz.value, decay, id.length_m.value
        ),
    };
    let mut panel = Panel::new(title, "t [s]", "angle as counted [rad]");
    panel.series = vec![
        Series {
            label: "measured".into(),
            points: swing
                .iter()
                .map(|(i, r)| (*i as f64 * ts, r.angle))
                .collect(),
            style: Style::Points,
        },
        Series {
            label: "fitted swing".into(),
            points: swing
                .iter()
                .enumerate()
                .map(|(k, (i, _))| {
                    let (a, b) = basis(k);
                    (*i as f64 * ts, s.centre_rad + ca * a + cb * b)
                })
                .collect(),
            style: Style::Line,
        },
    ];
    panel
}
