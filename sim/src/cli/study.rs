//! `controller study`: the estimator comparison, the delay-aware against the naive gain, the
//! region of attraction (from `controller sim` runs) and the crane moves (on the rig's
//! physics), each as a table (or `--json`).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use crate::study::{
    self, Boundary, DelayRow, EstimatorOptions, EstimatorRow, RoaOptions, RoaRow, StudyError,
    StudyPlant,
};
use controller::cli::{Failure, load_config};
use controller::plot::{Panel, Series, Style};

/// Arguments of `controller study`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    pub study: Study,
}

/// The studies.
#[derive(Debug, Clone, clap::Subcommand)]
pub enum Study {
    /// Steady-state Kalman filter against finite differences: RMS angle, chatter (RMS Δu), peak
    /// |u| and settling time, without and with encoder noise, on both plants.
    Estimators(EstimatorArgs),
    /// Delay-aware against naive gain with the one-sample delay of cyclic synchronous mode:
    /// gain and phase margins, and the step response.
    Delay(DelayArgs),
    /// Region of attraction: the largest initial angle and the largest angular-velocity kick the
    /// balancing controller recovers, for several saturation levels ±U_max.
    Roa(RoaArgs),
    /// Crane mode (the pendulum hanging as the load): move the cart to a target and leave the
    /// load still; trapezoid, ZV-shaped trapezoid, hanging LQR and MPC side by side.
    Crane(CraneArgs),
}

/// Arguments of `controller study crane`.
#[derive(Debug, Clone, clap::Args)]
pub struct CraneArgs {
    #[command(flatten)]
    pub common: Common,
    /// Target of the move, in m from the start.
    #[arg(long, value_name = "M", default_value_t = 0.3)]
    pub target: f64,
    /// Time of the open-loop moves, the shaper's delay included, in s.
    #[arg(long, value_name = "S", default_value_t = 2.0)]
    pub move_time: f64,
    /// Simulated seconds of every run.
    #[arg(long, value_name = "S", default_value_t = 6.0)]
    pub duration: f64,
    /// Diagonal of Q of the hanging LQR and the MPC: x, ẋ, ψ, ψ̇ (ψ the swing from hanging).
    #[arg(long, value_name = "W,W,W,W", value_delimiter = ',')]
    pub q: Option<Vec<f64>>,
    /// Input weight R of the hanging LQR and the MPC.
    #[arg(long, value_name = "W")]
    pub r: Option<f64>,
    /// Plot position, swing and command of the four moves (`.png` or `.svg`).
    #[arg(long, value_name = "FILE")]
    pub plot: Option<PathBuf>,
}

/// Options every study takes.
#[derive(Debug, Clone, clap::Args)]
pub struct Common {
    /// Base rig configuration (TOML); defaults to the embedded document-000 configuration.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Print the results as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `controller study estimators`.
#[derive(Debug, Clone, clap::Args)]
pub struct EstimatorArgs {
    #[command(flatten)]
    pub common: Common,
    /// Plant: `cart`, `rotary` or `both`.
    #[arg(long, value_parser = ["cart", "rotary", "both"], default_value = "both")]
    pub plant: String,
    /// Gaussian encoder noise of the noisy runs, in counts (standard deviation, both encoders).
    #[arg(long, value_name = "COUNTS", default_value_t = 1.0)]
    pub noise: f64,
    /// Simulated seconds of every run.
    #[arg(long, value_name = "S", default_value_t = 15.0)]
    pub duration: f64,
}

/// Arguments of `controller study delay`.
#[derive(Debug, Clone, clap::Args)]
pub struct DelayArgs {
    #[command(flatten)]
    pub common: Common,
    /// Simulated seconds of the step runs (default: the configuration's).
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    /// Sample period Ts = SYNC period, in s (default: the configuration's 0.01); the delay is
    /// one sample, so a longer Ts is a longer delay.
    #[arg(long, value_name = "S")]
    pub ts: Option<f64>,
    /// Plot the three step responses (`.png` or `.svg`).
    #[arg(long, value_name = "FILE")]
    pub plot: Option<PathBuf>,
}

/// Arguments of `controller study roa`.
#[derive(Debug, Clone, clap::Args)]
pub struct RoaArgs {
    #[command(flatten)]
    pub common: Common,
    /// Plant: `cart` (document 000) or `rotary` (document 001).
    #[arg(long, value_parser = ["cart", "rotary"], default_value = "cart")]
    pub plant: String,
    /// Balancing law: `lqr`, or `mpc` (constrained: `[controller.mpc]` of the configuration).
    #[arg(long, value_parser = ["lqr", "mpc"], default_value = "lqr")]
    pub law: String,
    /// Prediction horizon of the MPC, in stages (default: `controller.mpc.horizon`).
    #[arg(long, value_name = "N")]
    pub horizon: Option<usize>,
    /// MPC move blocking: samples per stage after the first `fine_stages` (default:
    /// `controller.mpc.block_samples`).
    #[arg(long, value_name = "SAMPLES")]
    pub block: Option<usize>,
    /// MPC travel (arm-angle) limit, in m (rad) (default: `controller.mpc.position_limit`).
    #[arg(long, value_name = "M")]
    pub position_limit: Option<f64>,
    /// MPC keeps the cart's servo in its linear range (`controller.mpc.servo_limits`).
    #[arg(long)]
    pub servo_limits: bool,
    /// MPC linearisations about these pendulum angles besides upright, in degrees
    /// (`controller.mpc.schedule_deg`).
    #[arg(long, value_name = "DEG,DEG,…", value_delimiter = ',')]
    pub schedule: Option<Vec<f64>>,
    /// MPC linearises the plant's nonlinear model along its predicted trajectory every cycle
    /// (`controller.mpc.relinearise`).
    #[arg(long)]
    pub relinearise: bool,
    /// Estimator of every run: `kalman` or `fd` (finite differences); default:
    /// `controller.estimator`.
    #[arg(long, value_parser = ["kalman", "fd"])]
    pub estimator: Option<String>,
    /// The Kalman filter predicts with the plant's nonlinear model
    /// (`controller.nonlinear_prediction`).
    #[arg(long)]
    pub nonlinear_prediction: bool,
    /// Saturation levels ±U_max, in V (comma-separated).
    #[arg(
        long,
        value_name = "V,V,…",
        value_delimiter = ',',
        default_value = "2,5,10"
    )]
    pub u_max: Vec<f64>,
    /// Simulated seconds of every run.
    #[arg(long, value_name = "S", default_value_t = 6.0)]
    pub duration: f64,
    /// Supervisor angle limit during the study, in degrees.
    #[arg(long, value_name = "DEG", default_value_t = 90.0)]
    pub angle_limit: f64,
    /// Largest initial angle searched, in degrees.
    #[arg(long, value_name = "DEG", default_value_t = 89.0)]
    pub max_angle: f64,
    /// Resolution of the angle boundary, in degrees.
    #[arg(long, value_name = "DEG", default_value_t = 0.25)]
    pub angle_tolerance: f64,
    /// Largest kick searched, in rad/s.
    #[arg(long, value_name = "RAD_S", default_value_t = 20.0)]
    pub max_kick: f64,
    /// Resolution of the kick boundary, in rad/s.
    #[arg(long, value_name = "RAD_S", default_value_t = 0.05)]
    pub kick_tolerance: f64,
    /// Search only the initial angle, not the kick.
    #[arg(long)]
    pub no_kicks: bool,
    /// Plot the boundaries and the edge runs (`.png` or `.svg`).
    #[arg(long, value_name = "FILE")]
    pub plot: Option<PathBuf>,
}

fn failure(e: StudyError) -> Failure {
    if e.is_usage() {
        Failure::usage(e)
    } else {
        Failure::runtime(e)
    }
}

fn check_plot_path(path: Option<&Path>) -> Result<(), Failure> {
    if let Some(p) = path {
        controller::plot::ImageFormat::from_path(p)
            .map_err(|e| Failure::usage(anyhow::anyhow!("--plot {e}")))?;
    }
    Ok(())
}

fn write_plot(path: &Path, size: (u32, u32), panels: &[Panel]) -> Result<(), Failure> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .map_err(|e| Failure::runtime(anyhow::anyhow!("--plot {}: {e}", path.display())))?;
    }
    controller::plot::render(path, size, panels)
        .map_err(|e| Failure::runtime(anyhow::anyhow!("{e}")))
}

/// Run `controller study`.
///
/// # Errors
/// Bad usage or configuration (exit code 2), a failed run or plot (exit code 1).
pub fn run(args: Args) -> Result<ExitCode, Failure> {
    match args.study {
        Study::Estimators(a) => estimators(a),
        Study::Delay(a) => delay(a),
        Study::Roa(a) => roa(a),
        Study::Crane(a) => crane(a),
    }
    .map(|text| {
        print!("{text}");
        ExitCode::SUCCESS
    })
}

fn plant(name: &str) -> StudyPlant {
    if name == "rotary" {
        StudyPlant::Rotary
    } else {
        StudyPlant::Cart
    }
}

fn opt(v: Option<f64>, digits: usize, unit: &str) -> String {
    match v {
        Some(v) => format!("{v:.digits$}{unit}"),
        None => "—".into(),
    }
}

fn estimators(args: EstimatorArgs) -> Result<String, Failure> {
    let base = load_config(args.common.config.as_deref())?;
    let options = EstimatorOptions {
        plants: match args.plant.as_str() {
            "cart" => vec![StudyPlant::Cart],
            "rotary" => vec![StudyPlant::Rotary],
            _ => vec![StudyPlant::Cart, StudyPlant::Rotary],
        },
        noise_counts: args.noise,
        duration_s: args.duration,
    };
    let rows = study::estimators(&base, &options).map_err(failure)?;
    if args.common.json {
        let json = serde_json::json!({
            "study": "estimators",
            "duration_s": options.duration_s,
            "settle_allowance_s": study::SETTLE_ALLOWANCE_S,
            "rows": rows,
        });
        return Ok(format!("{json:#}\n"));
    }
    Ok(estimator_table(&rows, options.duration_s))
}

/// The estimator study as a text table.
pub fn estimator_table(rows: &[EstimatorRow], duration_s: f64) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "controller study estimators: steady-state Kalman vs finite differences, {duration_s} s \
         runs; true plant state; settled window from the last step + {} s",
        study::SETTLE_ALLOWANCE_S
    );
    let _ = writeln!(
        out,
        "(cart: 0.1 m step at 3 s, 10 µm / 4096-count encoders; rotary: from {}°, {} rad arm \
         step at 3 s)",
        study::ROTARY_INITIAL_ANGLE_DEG,
        study::ROTARY_STEP_RAD
    );
    let _ = writeln!(
        out,
        "{:<7} {:<7} {:>6} {:>10} {:>13} {:>9} {:>8} {:>9} {:>9}  stop",
        "plant",
        "est.",
        "noise",
        "RMS angle",
        "RMS pos. err",
        "RMS Δu",
        "peak |u|",
        "settling",
        "overshoot"
    );
    for r in rows {
        let position_error = match r.plant {
            StudyPlant::Cart => format!("{:.3} mm", r.rms_position_error * 1e3),
            StudyPlant::Rotary => format!("{:.2} mrad", r.rms_position_error * 1e3),
        };
        let _ = writeln!(
            out,
            "{:<7} {:<7} {:>6} {:>9.4}° {:>13} {:>9.4} {:>8.3} {:>9} {:>9}  {}",
            r.plant.name(),
            r.estimator,
            format!("{:.1}", r.noise_counts),
            r.rms_angle_deg,
            position_error,
            r.rms_du,
            r.max_abs_u,
            opt(r.settling_time_s, 2, " s"),
            opt(r.overshoot_percent, 1, " %"),
            r.stop
        );
    }
    out
}

fn delay(args: DelayArgs) -> Result<String, Failure> {
    check_plot_path(args.plot.as_deref())?;
    let mut base = load_config(args.common.config.as_deref())?;
    if let Some(d) = args.duration {
        base.scenario.duration_s = d;
    }
    if let Some(ts) = args.ts {
        base.timing.sample_period_s = ts;
    }
    base.validate()
        .map_err(|e| Failure::usage(anyhow::anyhow!("{e}")))?;
    let rows = study::delay(&base).map_err(failure)?;
    if let Some(path) = &args.plot {
        write_plot(path, (1000, 900), &delay_panels(&rows))?;
    }
    if args.common.json {
        let json = serde_json::json!({ "study": "delay", "rows": rows });
        return Ok(format!("{json:#}\n"));
    }
    let mut out = delay_table(&rows);
    if let Some(path) = &args.plot {
        let _ = writeln!(out, "wrote {}", path.display());
    }
    Ok(out)
}

fn db(v: Option<f64>, infinite: &str) -> String {
    match v {
        Some(v) => format!("{v:+.2} dB"),
        None => infinite.into(),
    }
}

/// The delay study as text tables (margins, then step responses).
pub fn delay_table(rows: &[DelayRow]) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "controller study delay: naive DLQR (delay-free model, document 000's k) vs delay-aware \
         DLQR (u[k−1] in the state)"
    );
    let _ = writeln!(
        out,
        "margins: loop gain α at the plant input, stable α range from the eigenvalues of the \
         delay-augmented closed loop"
    );
    let _ = writeln!(
        out,
        "{:<33} {:<4} {:<42} {:>8} {:>7} {:>7} {:>10} {:>10} {:>9}",
        "loop", "mode", "k", "k_u", "ρ(α=1)", "α range", "lower GM", "upper GM", "PM"
    );
    for r in rows {
        let k = format!(
            "[{}]",
            r.gain
                .iter()
                .map(|v| format!("{v:.4}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
        let m = &r.margin;
        let range = format!(
            "{:.3}–{}",
            m.alpha_min,
            m.alpha_max.map_or("∞".into(), |a| format!("{a:.3}"))
        );
        let _ = writeln!(
            out,
            "{:<33} {:<4} {:<42} {:>8} {:>7.4} {:>7} {:>10} {:>10} {:>9}",
            r.name,
            r.mode,
            k,
            opt(r.delayed_input_gain, 4, ""),
            m.spectral_radius,
            range,
            db(m.lower_db, "−∞"),
            db(m.upper_db, "> 60 dB"),
            opt(m.phase_margin_deg, 1, "°"),
        );
    }
    let _ = writeln!(out, "step response (controller sim, true state):");
    let _ = writeln!(
        out,
        "{:<33} {:>9} {:>9} {:>8} {:>10} {:>10} {:>11}  stop",
        "loop", "settling", "overshoot", "peak |u|", "saturated", "RMS angle", "final error"
    );
    for r in rows {
        let s = &r.step;
        let _ = writeln!(
            out,
            "{:<33} {:>9} {:>9} {:>8.4} {:>8.2} s {:>9.4}° {:>8.2} mm  {}",
            r.name,
            opt(s.settling_time_s, 2, " s"),
            opt(s.overshoot_percent, 1, " %"),
            s.max_abs_u,
            s.saturated_s,
            s.rms_angle_deg,
            s.final_error * 1e3,
            s.stop
        );
    }
    out
}

fn delay_panels(rows: &[DelayRow]) -> Vec<Panel> {
    let mut position = Panel::new("cart position (true) — 0.1 m step", "t [s]", "x [m]");
    let mut angle = Panel::new("pendulum angle (true)", "t [s]", "φ [deg]");
    let mut command = Panel::new("controller output", "t [s]", "u [V]");
    for r in rows {
        let series = |f: &dyn Fn(&study::TruePoint) -> f64| Series {
            label: r.name.into(),
            points: r.points.iter().map(|p| (p.t, f(p))).collect(),
            style: Style::Line,
        };
        position.series.push(series(&|p| p.position));
        angle.series.push(series(&|p| p.angle.to_degrees()));
        command.series.push(series(&|p| p.u));
    }
    // Last, so that each loop has the same colour in every panel.
    if let Some(first) = rows.first() {
        position.series.push(Series {
            label: "reference".into(),
            points: first.points.iter().map(|p| (p.t, p.reference)).collect(),
            style: Style::Line,
        });
    }
    vec![position, angle, command]
}

fn roa(args: RoaArgs) -> Result<String, Failure> {
    check_plot_path(args.plot.as_deref())?;
    let mut base = load_config(args.common.config.as_deref())?;
    let mpc = &mut base.controller.mpc;
    if let Some(n) = args.horizon {
        mpc.horizon = n;
    }
    if let Some(b) = args.block {
        mpc.block_samples = b;
    }
    if let Some(l) = args.position_limit {
        mpc.position_limit = Some(l);
    }
    mpc.servo_limits |= args.servo_limits;
    mpc.relinearise |= args.relinearise;
    if let Some(angles) = &args.schedule {
        mpc.schedule_deg = angles.clone();
    }
    if let Some(e) = &args.estimator {
        base.controller.estimator = if e == "fd" {
            rig::Estimator::FiniteDifference
        } else {
            rig::Estimator::Kalman
        };
    }
    base.controller.nonlinear_prediction |= args.nonlinear_prediction;
    let options = RoaOptions {
        plant: plant(&args.plant),
        law: if args.law == "mpc" {
            rig::Law::Mpc
        } else {
            rig::Law::Lqr
        },
        u_max: args.u_max.clone(),
        duration_s: args.duration,
        angle_limit_deg: args.angle_limit,
        max_angle_deg: args.max_angle,
        angle_tolerance_deg: args.angle_tolerance,
        max_kick_rad_s: args.max_kick,
        kick_tolerance_rad_s: args.kick_tolerance,
        kicks: !args.no_kicks,
        ..RoaOptions::default()
    };
    let rows = study::roa(&base, &options).map_err(failure)?;
    if let Some(path) = &args.plot {
        write_plot(path, (1000, 1100), &roa_panels(&options, &rows))?;
    }
    if args.common.json {
        let json = serde_json::json!({
            "study": "roa",
            "plant": options.plant,
            "law": options.law,
            "duration_s": options.duration_s,
            "angle_limit_deg": options.angle_limit_deg,
            "recovered_within_deg": options.recovered_within_deg,
            "final_window_s": options.final_window_s,
            "kick_at_s": options.kick_at_s,
            "rows": rows,
        });
        return Ok(format!("{json:#}\n"));
    }
    let mut out = roa_table(&options, &rows);
    if let Some(path) = &args.plot {
        let _ = writeln!(out, "wrote {}", path.display());
    }
    Ok(out)
}

fn edge(b: &Boundary, digits: usize, unit: &str) -> String {
    let recovered = b
        .recovered
        .as_ref()
        .map_or("none".into(), |t| format!("{:.digits$}{unit}", t.value));
    let failed = b.failed.as_ref().map_or("— (range end)".into(), |t| {
        format!("{:.digits$}{unit} ({})", t.value, t.stop)
    });
    format!("{recovered} / {failed}")
}

/// The region-of-attraction study as a text table.
pub fn roa_table(options: &RoaOptions, rows: &[RoaRow]) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "controller study roa: {} plant, {} law; recovered = ran {} s to the end and |true angle| \
         ≤ {}° over the last {} s",
        options.plant.name(),
        match options.law {
            rig::Law::Lqr => "LQR",
            rig::Law::Mpc => "MPC",
        },
        options.duration_s,
        options.recovered_within_deg,
        options.final_window_s
    );
    let _ = writeln!(
        out,
        "(±U_max clamps the controller and the actuator; rail/arm and soft limits as configured; \
         supervisor angle limit {}°; kick at {} s from upright)",
        options.angle_limit_deg, options.kick_at_s
    );
    let _ = writeln!(
        out,
        "{:>6}  {:<40} {:<44} {:>4}",
        "U_max",
        "initial angle: recovered / failed (stop)",
        "kick: recovered / failed (stop)",
        "runs"
    );
    for r in rows {
        let kick = r
            .kick
            .as_ref()
            .map_or("not searched".into(), |b| edge(b, 2, " rad/s"));
        let runs = r.angle.runs + r.kick.as_ref().map_or(0, |b| b.runs);
        let _ = writeln!(
            out,
            "{:>4} V  {:<40} {:<44} {:>4}",
            r.u_max,
            edge(&r.angle, 2, "°"),
            kick,
            runs
        );
        if let Some(times) = r.angle.recovered.as_ref().and_then(|t| t.solve_times) {
            let _ = writeln!(out, "        largest recovered run: {times}");
        }
    }
    out
}

fn roa_panels(options: &RoaOptions, rows: &[RoaRow]) -> Vec<Panel> {
    let boundary = |title: &str, unit: &str, pick: &dyn Fn(&RoaRow) -> Option<&Boundary>| {
        let mut p = Panel::new(title, "U_max [V]", unit);
        let collect = |side: &dyn Fn(&Boundary) -> Option<f64>| -> Vec<(f64, f64)> {
            rows.iter()
                .filter_map(|r| pick(r).and_then(side).map(|v| (r.u_max, v)))
                .collect()
        };
        p.series.push(Series {
            label: "largest recovered".into(),
            points: collect(&|b| b.recovered.as_ref().map(|t| t.value)),
            style: Style::Line,
        });
        p.series.push(Series {
            label: "smallest failed".into(),
            points: collect(&|b| b.failed.as_ref().map(|t| t.value)),
            style: Style::Points,
        });
        p
    };
    let plant = options.plant.name();
    let mut panels = vec![boundary(
        &format!("{plant}: region of attraction — initial angle"),
        "initial angle [deg]",
        &|r| Some(&r.angle),
    )];
    if options.kicks {
        panels.push(boundary(
            &format!("{plant}: region of attraction — angular-velocity kick"),
            "kick [rad/s]",
            &|r| r.kick.as_ref(),
        ));
    }
    let (position_label, position_scale) = match options.plant {
        StudyPlant::Cart => ("cart position x [m]", 1.0),
        StudyPlant::Rotary => ("arm angle θ [deg]", 180.0 / std::f64::consts::PI),
    };
    let mut angle = Panel::new(
        format!("{plant}: true pendulum angle from the largest recovered initial angle"),
        "t [s]",
        "angle [deg]",
    );
    let mut position = Panel::new(
        format!("{plant}: true position at the edge (line: recovered, dots: failed)"),
        "t [s]",
        position_label,
    );
    for r in rows {
        if let Some(t) = &r.angle.recovered {
            angle.series.push(Series {
                label: format!("U_max {} V: {:.2}°", r.u_max, t.value),
                points: t
                    .trajectory
                    .iter()
                    .map(|p| (p.t, p.angle.to_degrees()))
                    .collect(),
                style: Style::Line,
            });
        }
    }
    for r in rows {
        for (trial, style) in [
            (&r.angle.recovered, Style::Line),
            (&r.angle.failed, Style::Points),
        ] {
            if let Some(t) = trial {
                position.series.push(Series {
                    label: format!(
                        "U_max {} V: {:.2}° ({})",
                        r.u_max,
                        t.value,
                        if t.recovered { "recovered" } else { t.stop }
                    ),
                    points: t
                        .trajectory
                        .iter()
                        .map(|p| (p.t, p.position * position_scale))
                        .collect(),
                    style,
                });
            }
        }
    }
    panels.push(angle);
    panels.push(position);
    panels
}

fn crane(args: CraneArgs) -> Result<String, Failure> {
    check_plot_path(args.plot.as_deref())?;
    let base = load_config(args.common.config.as_deref())?;
    let defaults = crate::crane::CraneOptions::default();
    let q = match args.q.as_deref() {
        None => defaults.q,
        Some(&[a, b, c, d]) => [a, b, c, d],
        Some(other) => {
            return Err(Failure::usage(anyhow::anyhow!(
                "--q {other:?}: expected four weights x, ẋ, ψ, ψ̇"
            )));
        }
    };
    let options = crate::crane::CraneOptions {
        target_m: args.target,
        move_s: args.move_time,
        duration_s: args.duration,
        q,
        r: args.r.unwrap_or(defaults.r),
        ..defaults
    };
    let rows = crate::crane::crane(&base, &options).map_err(failure)?;
    if let Some(path) = &args.plot {
        let panel = |title: &str, unit: &str, pick: &dyn Fn(&crate::crane::CranePoint) -> f64| {
            let mut p = Panel::new(title, "t [s]", unit);
            p.series = rows
                .iter()
                .map(|r| Series {
                    label: r.name.to_string(),
                    points: r.points.iter().map(|q| (q.t, pick(q))).collect(),
                    style: Style::Line,
                })
                .collect();
            p
        };
        write_plot(
            path,
            (1000, 900),
            &[
                panel("cart position x", "x [m]", &|q| q.position),
                panel("load swing ψ from hanging", "[deg]", &|q| {
                    q.swing.to_degrees()
                }),
                panel("command u", "[V]", &|q| q.u),
            ],
        )?;
    }
    if args.common.json {
        let json = serde_json::json!({
            "study": "crane",
            "target_m": options.target_m,
            "move_s": options.move_s,
            "duration_s": options.duration_s,
            "tolerance_m": options.tolerance_m,
            "rows": rows,
        });
        return Ok(format!("{json:#}\n"));
    }
    let mut out = String::new();
    let _ = writeln!(
        out,
        "controller study crane: cart to {} m with the load hanging; open-loop moves take {} s \
         (shaper included); arrived = within {} mm from then on; residual sway = max |swing| after \
         the move ends",
        options.target_m,
        options.move_s,
        options.tolerance_m * 1e3
    );
    let _ = writeln!(
        out,
        "{:<22} {:>14} {:>16} {:>13} {:>12}",
        "move", "time to 1 mm", "residual sway", "peak |u|", "peak |x|"
    );
    for r in &rows {
        let _ = writeln!(
            out,
            "{:<22} {:>14} {:>15.3}° {:>11.3} V {:>10.3} m{}",
            r.name,
            opt(r.time_to_target_s, 2, " s"),
            r.residual_sway_deg,
            r.peak_command,
            r.peak_travel_m,
            r.fallbacks
                .filter(|&n| n > 0)
                .map_or(String::new(), |n| format!("  ({n} LQR fallbacks)"))
        );
    }
    if let Some(path) = &args.plot {
        let _ = writeln!(out, "wrote {}", path.display());
    }
    Ok(out)
}
