//! Controller studies: the steady-state Kalman filter against finite differences, the
//! delay-aware gain against the naive one, and the region of attraction of the balancing
//! controller.
//!
//! Every closed-loop figure comes from `controller sim` runs ([`crate::run`]: virtual time,
//! simulated bus, the real emulators) and is read from the plant's ground truth, never from the
//! controller's own estimate. The gain margins are pure numerics on the `design` crate's discrete
//! model: the eigenvalues of the delay-augmented closed loop, cross-checked against the discrete
//! loop transfer function. Nothing here reads a clock or touches a socket.

use std::time::Duration;

use design::{Complex, DMatrix, DVector};
use serde::Serialize;

use crate::{self as sim, SimError, SimOptions, SimOutcome};
use controller::control::supervisor::StopCause;
use controller::plan::Plan;
use controller::telemetry::Phase;

/// Why a study could not run.
#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    /// The configuration a study derived is invalid.
    #[error("{0}")]
    Config(#[from] rig::ConfigError),
    /// A simulated run failed to boot or to design its controller.
    #[error("{0}")]
    Sim(#[from] SimError),
    /// The design numerics failed.
    #[error("design: {0}")]
    Design(#[from] design::DesignError),
    /// A study parameter is out of range.
    #[error("{0}")]
    Parameter(String),
}

impl StudyError {
    /// The error is the user's configuration or arguments (exit code 2), not a failed run.
    pub fn is_usage(&self) -> bool {
        matches!(
            self,
            StudyError::Config(_)
                | StudyError::Design(_)
                | StudyError::Parameter(_)
                | StudyError::Sim(SimError::Plan(_))
        )
    }
}

/// The plant a study runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum StudyPlant {
    Cart,
    Rotary,
}

impl StudyPlant {
    /// The name on the command line and in tables.
    pub fn name(self) -> &'static str {
        match self {
            StudyPlant::Cart => "cart",
            StudyPlant::Rotary => "rotary",
        }
    }
}

/// Seconds after the last reference step from which a run counts as settled in the estimator
/// study (document 000's step settles in about 4 s).
pub const SETTLE_ALLOWANCE_S: f64 = 5.0;

/// The arm step of the rotary plant's scenario, in rad, at 3 s (the cart's is document 000's
/// 0.1 m).
pub const ROTARY_STEP_RAD: f64 = 0.5;

/// Initial pendulum angle of the rotary plant's scenario, in degrees.
pub const ROTARY_INITIAL_ANGLE_DEG: f64 = 3.0;

/// `base` turned into a validated configuration of `plant`. A rotary run whose scenario is still
/// the cart's default gets the rotary scenario: start at 3°, arm step of 0.5 rad at 3 s.
///
/// # Errors
/// The derived configuration is invalid.
pub fn config_for(base: &rig::Config, plant: StudyPlant) -> Result<rig::Config, StudyError> {
    let mut c = base.clone();
    match plant {
        StudyPlant::Cart => {
            c.plant.kind = rig::PlantKind::Cart;
            if c.drive.mode == rig::DriveMode::Voltage {
                c.drive.mode = rig::DriveMode::CyclicSynchronousVelocity;
            }
        }
        StudyPlant::Rotary => {
            let was_cart = c.plant.kind == rig::PlantKind::Cart;
            c.plant.kind = rig::PlantKind::Rotary;
            if was_cart && c.scenario.steps == rig::ScenarioConfig::default().steps {
                c.scenario.steps = vec![rig::Step {
                    value: ROTARY_STEP_RAD,
                    at_s: 3.0,
                }];
                if c.scenario.initial_angle_deg == 0.0 {
                    c.scenario.initial_angle_deg = ROTARY_INITIAL_ANGLE_DEG;
                }
            }
        }
    }
    c.apply_plant_defaults();
    c.sync_catalogue_timing()?;
    c.validate()?;
    Ok(c)
}

fn run(config: &rig::Config) -> Result<SimOutcome, StudyError> {
    Ok(sim::run(config, &SimOptions::default())?)
}

/// One control cycle of a run with the plant's true state at the controller's sample instant.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TruePoint {
    /// Loop time, in s.
    pub t: f64,
    /// True cart position (m) or arm angle (rad).
    pub position: f64,
    /// True pendulum angle from upright, in rad (wrapped to ±π).
    pub angle: f64,
    /// Position reference.
    pub reference: f64,
    /// Command sent this cycle.
    pub u: f64,
}

/// The balancing (and swinging-up) cycles of `outcome` with the true plant state at each; the
/// estimate where no ground truth was recorded.
pub fn true_points(outcome: &SimOutcome) -> Vec<TruePoint> {
    let epoch = bus::sim::SimConfig::default().epoch;
    let plan = &outcome.plan;
    outcome
        .rows
        .iter()
        .filter(|r| matches!(r.phase, Phase::Balancing | Phase::SwingUp))
        .map(|r| {
            let truth = outcome.boot_time.and_then(|boot| {
                let at = epoch + boot + Duration::from_secs_f64(r.time_s.max(0.0));
                let i = outcome
                    .truth
                    .partition_point(|(ts, _)| ts.since_epoch() <= at);
                i.checked_sub(1).and_then(|i| outcome.truth.get(i))
            });
            let (position, angle) = match truth {
                Some((_, s)) => (
                    s.position[0],
                    controller::control::swing_up::wrap_angle(s.position[1]),
                ),
                None => (
                    r.estimate[plan.position_index],
                    r.estimate[plan.angle_index],
                ),
            };
            TruePoint {
                t: r.time_s,
                position,
                angle,
                reference: r.reference,
                u: r.u,
            }
        })
        .collect()
}

fn rms(values: impl Iterator<Item = f64>) -> f64 {
    let (sum, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v * v, n + 1));
    if n == 0 { 0.0 } else { (sum / n as f64).sqrt() }
}

/// RMS of the command increments Δu = u[k] − u[k−1] of consecutive cycles: the chatter.
pub fn rms_du(points: &[TruePoint]) -> f64 {
    rms(points.windows(2).map(|w| w[1].u - w[0].u))
}

// ---------------------------------------------------------------------------------------------
// Estimators

/// Options of the estimator study.
#[derive(Debug, Clone, PartialEq)]
pub struct EstimatorOptions {
    /// Plants to run.
    pub plants: Vec<StudyPlant>,
    /// Encoder noise of the noisy runs, in counts (standard deviation, both encoders).
    pub noise_counts: f64,
    /// Simulated duration of every run, in s.
    pub duration_s: f64,
}

impl Default for EstimatorOptions {
    fn default() -> Self {
        EstimatorOptions {
            plants: vec![StudyPlant::Cart, StudyPlant::Rotary],
            noise_counts: 1.0,
            duration_s: 15.0,
        }
    }
}

/// The figures of one estimator run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EstimatorRow {
    pub plant: StudyPlant,
    /// `kalman` or `fd`.
    pub estimator: &'static str,
    /// Gaussian encoder noise, in counts (on top of the quantisation).
    pub noise_counts: f64,
    /// Why the run stopped (`requested` = ran to its end).
    pub stop: &'static str,
    /// Start of the settled window (loop time, s): last step + [`SETTLE_ALLOWANCE_S`].
    pub window_start_s: f64,
    /// RMS true pendulum angle in the settled window, in degrees.
    pub rms_angle_deg: f64,
    /// RMS true position error (position − reference) in the settled window.
    pub rms_position_error: f64,
    /// RMS of Δu in the settled window (chatter).
    pub rms_du: f64,
    /// Peak |u| over the whole run.
    pub max_abs_u: f64,
    /// 2 % settling time of the step (None: not inside the band at the end).
    pub settling_time_s: Option<f64>,
    /// Overshoot of the step, in %.
    pub overshoot_percent: Option<f64>,
}

/// The settled window's start for a scenario: the last step plus the allowance, or half the run.
pub fn window_start(config: &rig::Config) -> f64 {
    config
        .scenario
        .steps
        .iter()
        .map(|s| s.at_s)
        .fold(None, |m: Option<f64>, t| Some(m.map_or(t, |m| m.max(t))))
        .map_or(0.5 * config.scenario.duration_s, |t| t + SETTLE_ALLOWANCE_S)
}

/// The figures of `outcome` for the estimator study.
pub fn estimator_figures(
    config: &rig::Config,
    outcome: &SimOutcome,
    plant: StudyPlant,
) -> EstimatorRow {
    let points = true_points(outcome);
    let from = window_start(config);
    let settled: Vec<TruePoint> = points.iter().copied().filter(|p| p.t >= from).collect();
    EstimatorRow {
        plant,
        estimator: match config.controller.estimator {
            rig::Estimator::Kalman => "kalman",
            rig::Estimator::FiniteDifference => "fd",
        },
        noise_counts: config.encoders.pendulum_noise_counts,
        stop: outcome.stop.name(),
        window_start_s: from,
        rms_angle_deg: rms(settled.iter().map(|p| p.angle)).to_degrees(),
        rms_position_error: rms(settled.iter().map(|p| p.position - p.reference)),
        rms_du: rms_du(&settled),
        max_abs_u: outcome.summary.max_abs_u,
        settling_time_s: outcome.summary.settling_time_s,
        overshoot_percent: outcome.summary.overshoot_percent,
    }
}

/// Kalman and finite differences, without and with encoder noise, on each plant.
///
/// # Errors
/// An invalid derived configuration or a run that does not boot.
pub fn estimators(
    base: &rig::Config,
    options: &EstimatorOptions,
) -> Result<Vec<EstimatorRow>, StudyError> {
    if !(options.noise_counts.is_finite() && options.noise_counts >= 0.0) {
        return Err(StudyError::Parameter(format!(
            "--noise {}: must be a finite number >= 0 counts",
            options.noise_counts
        )));
    }
    let mut rows = Vec::new();
    for &plant in &options.plants {
        let mut plant_base = config_for(base, plant)?;
        plant_base.scenario.duration_s = options.duration_s;
        let from = window_start(&plant_base);
        if !(options.duration_s.is_finite() && options.duration_s >= from + 1.0) {
            return Err(StudyError::Parameter(format!(
                "--duration {}: the {} run needs at least 1 s after its settled window starts \
                 ({from} s)",
                options.duration_s,
                plant.name()
            )));
        }
        for noise in [0.0, options.noise_counts] {
            for estimator in [rig::Estimator::Kalman, rig::Estimator::FiniteDifference] {
                let mut c = plant_base.clone();
                c.controller.estimator = estimator;
                c.encoders.cart_noise_counts = noise;
                c.encoders.pendulum_noise_counts = noise;
                c.validate()?;
                let outcome = run(&c)?;
                rows.push(estimator_figures(&c, &outcome, plant));
            }
            if options.noise_counts == 0.0 {
                break;
            }
        }
    }
    Ok(rows)
}

// ---------------------------------------------------------------------------------------------
// Delay: gain margins and step responses

/// Closed loop of the discrete plant (F, G) whose input is the command of `delay_steps` samples
/// ago, under `u[k] = −k·x[k] − k_u·u[k−1]`, with the loop gain `alpha` at the plant input
/// (what the plant receives is `alpha` times the command).
///
/// State `[x; u[k−d]; …; u[k−1]]`. The command in flight is the controller's own memory, so
/// `alpha` scales what reaches the plant, not `k_u`: that is the loop transfer broken at the
/// plant input, the classical gain margin (a servo gain that is `alpha` times the nominal one).
pub fn closed_loop(
    f: &DMatrix<f64>,
    g: &DMatrix<f64>,
    k: &DVector<f64>,
    k_u: Option<f64>,
    delay_steps: usize,
    alpha: f64,
) -> DMatrix<f64> {
    let n = f.nrows();
    let size = n + delay_steps;
    let mut m = DMatrix::zeros(size, size);
    m.view_mut((0, 0), (n, n)).copy_from(f);
    if delay_steps == 0 {
        for i in 0..n {
            for j in 0..n {
                m[(i, j)] -= alpha * g[(i, 0)] * k[j];
            }
        }
        return m;
    }
    // The oldest command acts on the plant; the register shifts; the newest is the law's output.
    for i in 0..n {
        m[(i, n)] = alpha * g[(i, 0)];
    }
    for s in 0..delay_steps - 1 {
        m[(n + s, n + s + 1)] = 1.0;
    }
    let newest = n + delay_steps - 1;
    for j in 0..n {
        m[(newest, j)] = -k[j];
    }
    m[(newest, newest)] -= k_u.unwrap_or(0.0);
    m
}

/// The discrete loop transfer `L(e^{jωTs})` broken at the plant input: `1 + α·L = 0` on the
/// boundary of stability. `L(z) = z^{−d} · k·(zI − F)⁻¹G / (1 + k_u z⁻¹)`.
pub fn loop_transfer(
    f: &DMatrix<f64>,
    g: &DMatrix<f64>,
    k: &DVector<f64>,
    k_u: Option<f64>,
    delay_steps: usize,
    omega_ts: f64,
) -> Option<Complex<f64>> {
    let n = f.nrows();
    let z = Complex::new(omega_ts.cos(), omega_ts.sin());
    let a = DMatrix::from_fn(n, n, |i, j| {
        let identity = if i == j { z } else { Complex::new(0.0, 0.0) };
        identity - Complex::new(f[(i, j)], 0.0)
    });
    let b = DMatrix::from_fn(n, 1, |i, _| Complex::new(g[(i, 0)], 0.0));
    let x = a.lu().solve(&b)?;
    let kx: Complex<f64> = (0..n).map(|i| x[(i, 0)] * k[i]).sum();
    let zinv = z.inv();
    let delay = zinv.powu(delay_steps as u32);
    let memory = if delay_steps > 0 {
        Complex::new(1.0, 0.0) + zinv * k_u.unwrap_or(0.0)
    } else {
        Complex::new(1.0, 0.0)
    };
    Some(delay * kx / memory)
}

/// Stability margins of a loop.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Margin {
    /// Spectral radius of the nominal closed loop (α = 1).
    pub spectral_radius: f64,
    /// Smallest loop gain that keeps the loop stable (0: stable down to open loop).
    pub alpha_min: f64,
    /// Largest loop gain that keeps the loop stable (None: stable up to the search limit).
    pub alpha_max: Option<f64>,
    /// Lower gain margin, in dB (negative; None: −∞).
    pub lower_db: Option<f64>,
    /// Upper gain margin, in dB (None: beyond the search limit).
    pub upper_db: Option<f64>,
    /// Phase margin, in degrees: the smallest over the gain crossovers (None: no crossover).
    pub phase_margin_deg: Option<f64>,
    /// Frequency of that gain crossover, in rad/s.
    pub crossover_rad_s: Option<f64>,
    /// Loop gains −1/L(e^{jωTs}) where the loop transfer crosses the negative real axis, with
    /// their frequency (rad/s): the Nyquist view of the same margins.
    pub phase_crossings: Vec<(f64, f64)>,
}

/// Largest loop gain the search looks at.
pub const ALPHA_SEARCH_LIMIT: f64 = 1e3;

fn spectral_radius(m: &DMatrix<f64>) -> Result<f64, StudyError> {
    Ok(design::spectral_radius(&design::eigenvalues(m)?))
}

/// Gain and phase margins of the loop (see [`closed_loop`]): the α interval around 1 where every
/// eigenvalue of the closed loop is inside the unit circle, found by a geometric scan
/// (×1.02 per step) and refined by bisection to 1e-9 relative; the phase margin from the loop
/// transfer on a fine frequency grid up to Nyquist.
///
/// # Errors
/// The nominal loop (α = 1) is unstable, or an eigenvalue computation fails.
pub fn margins(
    f: &DMatrix<f64>,
    g: &DMatrix<f64>,
    k: &DVector<f64>,
    k_u: Option<f64>,
    delay_steps: usize,
    ts: f64,
) -> Result<Margin, StudyError> {
    let radius = |alpha: f64| spectral_radius(&closed_loop(f, g, k, k_u, delay_steps, alpha));
    let stable = |alpha: f64| radius(alpha).map(|r| r < 1.0);
    let nominal = radius(1.0)?;
    if nominal >= 1.0 {
        return Err(StudyError::Parameter(format!(
            "the nominal closed loop is unstable (spectral radius {nominal:.4}): no margins"
        )));
    }
    let refine = |mut inside: f64, mut outside: f64| -> Result<f64, StudyError> {
        while (outside - inside).abs() > 1e-9 * inside.abs().max(1e-12) {
            let mid = 0.5 * (inside + outside);
            if stable(mid)? {
                inside = mid;
            } else {
                outside = mid;
            }
        }
        Ok(inside)
    };
    const STEP: f64 = 1.02;
    let mut alpha_max = None;
    let mut a = 1.0;
    while a < ALPHA_SEARCH_LIMIT {
        let next = a * STEP;
        if !stable(next)? {
            alpha_max = Some(refine(a, next)?);
            break;
        }
        a = next;
    }
    let mut alpha_min = 0.0;
    let mut a = 1.0;
    while a > 1.0 / ALPHA_SEARCH_LIMIT {
        let next = a / STEP;
        if !stable(next)? {
            alpha_min = refine(a, next)?;
            break;
        }
        a = next;
    }
    if alpha_min == 0.0 && !stable(0.0)? {
        alpha_min = refine(a, 0.0)?;
    }

    // The Nyquist view: gain crossovers (|L| = 1) and phase crossovers (L real and negative).
    let points = 20_000;
    let nyquist = std::f64::consts::PI;
    // Log-spaced from 1e-4 of Nyquist up to (not including) Nyquist.
    let w = |i: usize| nyquist * 1e-4_f64.powf(1.0 - i as f64 / points as f64);
    let l = |wt: f64| loop_transfer(f, g, k, k_u, delay_steps, wt);
    let mut phase_margin: Option<(f64, f64)> = None;
    let mut phase_crossings = Vec::new();
    let mut previous: Option<(f64, Complex<f64>)> = None;
    // The grid stops short of Nyquist, where L is real: that end is looked at on its own.
    for i in 0..points {
        let wt = w(i);
        let Some(value) = l(wt) else {
            previous = None;
            continue;
        };
        if let Some((wp, vp)) = previous {
            if (vp.norm() - 1.0).signum() != (value.norm() - 1.0).signum() {
                let (mut lo, mut hi) = (wp, wt);
                for _ in 0..60 {
                    let mid = 0.5 * (lo + hi);
                    match l(mid) {
                        Some(v) if (v.norm() - 1.0).signum() == (vp.norm() - 1.0).signum() => {
                            lo = mid
                        }
                        _ => hi = mid,
                    }
                }
                if let Some(v) = l(0.5 * (lo + hi)) {
                    // 1 + L = 0 needs arg L = ±180°: the margin is arg L + 180°, in (−180, 180].
                    let pm = wrap_degrees(v.arg().to_degrees() + 180.0);
                    if phase_margin.is_none_or(|(best, _)| pm.abs() < best.abs()) {
                        phase_margin = Some((pm, 0.5 * (lo + hi) / ts));
                    }
                }
            }
            if vp.im.signum() != value.im.signum() {
                let (mut lo, mut hi) = (wp, wt);
                for _ in 0..60 {
                    let mid = 0.5 * (lo + hi);
                    match l(mid) {
                        Some(v) if v.im.signum() == vp.im.signum() => lo = mid,
                        _ => hi = mid,
                    }
                }
                match l(0.5 * (lo + hi)) {
                    Some(v) if v.re < 0.0 => {
                        phase_crossings.push((0.5 * (lo + hi) / ts, -1.0 / v.re));
                    }
                    _ => {}
                }
            }
        }
        previous = Some((wt, value));
    }
    if let Some(v) = l(nyquist).filter(|v| v.re < 0.0) {
        phase_crossings.push((nyquist / ts, -1.0 / v.re));
    }
    let db = |a: f64| 20.0 * a.log10();
    Ok(Margin {
        spectral_radius: nominal,
        alpha_min,
        alpha_max,
        lower_db: (alpha_min > 0.0).then(|| db(alpha_min)),
        upper_db: alpha_max.map(db),
        phase_margin_deg: phase_margin.map(|(pm, _)| pm),
        crossover_rad_s: phase_margin.map(|(_, w)| w),
        phase_crossings,
    })
}

fn wrap_degrees(d: f64) -> f64 {
    let r = d.rem_euclid(360.0);
    if r > 180.0 { r - 360.0 } else { r }
}

/// The step-response figures of one run (ground truth).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StepFigures {
    pub stop: &'static str,
    pub settling_time_s: Option<f64>,
    pub overshoot_percent: Option<f64>,
    pub max_abs_u: f64,
    pub saturated_s: f64,
    pub rms_angle_deg: f64,
    pub final_error: f64,
}

impl StepFigures {
    fn of(outcome: &SimOutcome) -> Self {
        let s = &outcome.summary;
        StepFigures {
            stop: outcome.stop.name(),
            settling_time_s: s.settling_time_s,
            overshoot_percent: s.overshoot_percent,
            max_abs_u: s.max_abs_u,
            saturated_s: s.saturated_s,
            rms_angle_deg: s.rms_angle_deg,
            final_error: s.final_error,
        }
    }
}

/// One loop of the delay study.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DelayRow {
    /// What the row is.
    pub name: &'static str,
    /// Drive mode: `pv` (command on receipt) or `csv` (at the next SYNC).
    pub mode: &'static str,
    /// Samples between computing a command and the drive applying it.
    pub delay_steps: usize,
    /// State gain k.
    pub gain: Vec<f64>,
    /// Gain on the command in flight, k_u (delay-aware design only).
    pub delayed_input_gain: Option<f64>,
    pub margin: Margin,
    pub step: StepFigures,
    /// The run's true trajectory (for the plot).
    #[serde(skip)]
    pub points: Vec<TruePoint>,
}

/// The naive gain (DLQR on the delay-free model, document 000's k) and the delay-aware gain
/// (DLQR on the model with the command in flight), each on the loop it was designed for and the
/// naive one also on the delayed loop: margins and the step response of `controller sim`.
///
/// # Errors
/// An invalid derived configuration, a design failure or a run that does not boot.
pub fn delay(base: &rig::Config) -> Result<Vec<DelayRow>, StudyError> {
    let mut base = config_for(base, StudyPlant::Cart)?;
    base.controller.gain.clear();
    base.controller.integral = false;
    base.controller.swing_up = false;
    let with_mode = |mode, gain: Vec<f64>| -> Result<rig::Config, StudyError> {
        let mut c = base.clone();
        c.drive.mode = mode;
        c.controller.gain = gain;
        c.validate()?;
        Ok(c)
    };
    let pv = rig::DriveMode::ProfileVelocity;
    let csv = rig::DriveMode::CyclicSynchronousVelocity;
    let naive_plan = controller::plan::plan(&with_mode(pv, Vec::new())?).map_err(SimError::from)?;
    let naive: Vec<f64> = naive_plan.gains.state.iter().copied().collect();
    let discrete = design::discretize(&naive_plan.plant, naive_plan.sample_period_s)?;
    let cases = [
        (
            "naive k, no delay (design case)",
            "pv",
            with_mode(pv, naive.clone())?,
        ),
        (
            "naive k, one-sample delay",
            "csv",
            with_mode(csv, naive.clone())?,
        ),
        (
            "delay-aware k, one-sample delay",
            "csv",
            with_mode(csv, Vec::new())?,
        ),
    ];
    let mut rows = Vec::new();
    for (name, mode, config) in cases {
        let plan: Plan = controller::plan::plan(&config).map_err(SimError::from)?;
        let margin = margins(
            &discrete.f,
            &discrete.g,
            &plan.gains.state,
            plan.gains.delayed_input,
            plan.delay_steps,
            plan.sample_period_s,
        )?;
        let outcome = run(&config)?;
        rows.push(DelayRow {
            name,
            mode,
            delay_steps: plan.delay_steps,
            gain: plan.gains.state.iter().copied().collect(),
            delayed_input_gain: plan.gains.delayed_input,
            margin,
            step: StepFigures::of(&outcome),
            points: true_points(&outcome),
        });
    }
    Ok(rows)
}

// ---------------------------------------------------------------------------------------------
// Region of attraction

/// Options of the region-of-attraction study.
#[derive(Debug, Clone, PartialEq)]
pub struct RoaOptions {
    pub plant: StudyPlant,
    /// The balancing law of every run (`controller.law`).
    pub law: rig::Law,
    /// Saturation levels ±U_max to study (controller and actuator), in V.
    pub u_max: Vec<f64>,
    /// Simulated duration of every run, in s.
    pub duration_s: f64,
    /// Supervisor's angle limit during the study, in degrees (the configured 30° would hide
    /// the controller's own limit).
    pub angle_limit_deg: f64,
    /// Largest initial angle searched, in degrees.
    pub max_angle_deg: f64,
    /// Resolution of the angle boundary, in degrees.
    pub angle_tolerance_deg: f64,
    /// Largest angular-velocity kick searched, in rad/s.
    pub max_kick_rad_s: f64,
    /// Resolution of the kick boundary, in rad/s.
    pub kick_tolerance_rad_s: f64,
    /// When the kick hits (after the release), in s.
    pub kick_at_s: f64,
    /// Recovered: |true angle| within this over the last [`RoaOptions::final_window_s`], degrees.
    pub recovered_within_deg: f64,
    /// Length of the final window, in s.
    pub final_window_s: f64,
    /// Search the kick boundary too.
    pub kicks: bool,
}

impl Default for RoaOptions {
    fn default() -> Self {
        RoaOptions {
            plant: StudyPlant::Cart,
            law: rig::Law::Lqr,
            u_max: vec![2.0, 5.0, 10.0],
            duration_s: 6.0,
            angle_limit_deg: 90.0,
            max_angle_deg: 89.0,
            angle_tolerance_deg: 0.25,
            max_kick_rad_s: 20.0,
            kick_tolerance_rad_s: 0.05,
            kick_at_s: 0.5,
            recovered_within_deg: 1.0,
            final_window_s: 1.0,
            kicks: true,
        }
    }
}

impl RoaOptions {
    fn check(&self) -> Result<(), StudyError> {
        let bad = |what: &str, v: f64, want: &str| {
            Err(StudyError::Parameter(format!("{what} {v}: {want}")))
        };
        for &u in &self.u_max {
            if !(u.is_finite() && u > 0.0) {
                return bad("--u-max", u, "saturation must be a finite number > 0 V");
            }
        }
        if self.u_max.is_empty() {
            return Err(StudyError::Parameter(
                "--u-max: give at least one saturation level".into(),
            ));
        }
        if !(self.duration_s.is_finite() && self.duration_s > self.final_window_s + 0.5) {
            return bad(
                "--duration",
                self.duration_s,
                "must exceed the final window by 0.5 s",
            );
        }
        if !(self.angle_tolerance_deg.is_finite() && self.angle_tolerance_deg > 0.0) {
            return bad(
                "--angle-tolerance",
                self.angle_tolerance_deg,
                "must be a finite number > 0°",
            );
        }
        if !(self.kick_tolerance_rad_s.is_finite() && self.kick_tolerance_rad_s > 0.0) {
            return bad(
                "--kick-tolerance",
                self.kick_tolerance_rad_s,
                "must be a finite number > 0 rad/s",
            );
        }
        if !(self.angle_limit_deg.is_finite() && self.angle_limit_deg > 0.0) {
            return bad(
                "--angle-limit",
                self.angle_limit_deg,
                "must be a finite number > 0°",
            );
        }
        if !(self.max_angle_deg.is_finite() && self.max_angle_deg > 0.0) {
            return bad(
                "--max-angle",
                self.max_angle_deg,
                "must be a finite number > 0°",
            );
        }
        if !(self.max_kick_rad_s.is_finite() && self.max_kick_rad_s > 0.0) {
            return bad(
                "--max-kick",
                self.max_kick_rad_s,
                "must be a finite number > 0 rad/s",
            );
        }
        Ok(())
    }
}

/// One run of the search.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Trial {
    /// The initial angle (degrees) or kick (rad/s) tried.
    pub value: f64,
    pub recovered: bool,
    /// Why the run stopped.
    pub stop: &'static str,
    /// Peak |true angle| over the final window, in degrees.
    pub final_max_angle_deg: f64,
    /// Peak |true position| over the run (m or rad).
    pub max_abs_position: f64,
    /// Peak |u| over the run.
    pub max_abs_u: f64,
    /// Wall-clock time of the predictive law's cycles, as the controller's shell measured
    /// them (None: the law is the LQR).
    pub solve_times: Option<controller::telemetry::ComputeTimes>,
    /// The run's true trajectory, for the plot.
    #[serde(skip)]
    pub trajectory: Vec<TruePoint>,
}

/// The edge of the region found by bisection: the largest value that recovered and the
/// smallest that failed (None where the search range ends on that side).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Boundary {
    pub recovered: Option<Trial>,
    pub failed: Option<Trial>,
    /// Runs made.
    pub runs: usize,
}

impl Boundary {
    /// The largest recovered value (0 if nothing recovered).
    pub fn largest_recovered(&self) -> f64 {
        self.recovered.as_ref().map_or(0.0, |t| t.value)
    }
}

/// Bisection for the edge between recovery at small values and failure at large ones, on
/// `[lo, hi]` to `tolerance`. Both ends are tried first: when `hi` recovers the boundary is
/// beyond the range (`failed` is None); when `lo` fails there is no region (`recovered` is None).
/// The region need not be an interval; the edge found is one between a recovered and a failed
/// run no farther apart than `tolerance`.
///
/// # Errors
/// Whatever `trial` returns.
pub fn bisect<E>(
    lo: f64,
    hi: f64,
    tolerance: f64,
    mut trial: impl FnMut(f64) -> Result<Trial, E>,
) -> Result<Boundary, E> {
    let mut runs = 0;
    let mut try_at = |v: f64| {
        runs += 1;
        trial(v)
    };
    let top = try_at(hi)?;
    if top.recovered {
        return Ok(Boundary {
            recovered: Some(top),
            failed: None,
            runs,
        });
    }
    let bottom = try_at(lo)?;
    if !bottom.recovered {
        return Ok(Boundary {
            recovered: None,
            failed: Some(bottom),
            runs,
        });
    }
    let (mut good, mut bad) = (bottom, top);
    while bad.value - good.value > tolerance {
        let t = try_at(0.5 * (good.value + bad.value))?;
        if t.recovered {
            good = t;
        } else {
            bad = t;
        }
    }
    Ok(Boundary {
        recovered: Some(good),
        failed: Some(bad),
        runs,
    })
}

/// The boundaries for one saturation level.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RoaRow {
    /// ±U_max, in V (controller clamp and actuator limit).
    pub u_max: f64,
    /// Initial pendulum angle, in degrees (released at rest, upright controller).
    pub angle: Boundary,
    /// Angular-velocity kick from upright, in rad/s (None: not searched).
    pub kick: Option<Boundary>,
}

/// Judge a finished run: it ran to its end (stop requested) and the true pendulum angle stayed
/// within `within_deg` over the final `window_s`.
pub fn judge(outcome: &SimOutcome, value: f64, within_deg: f64, window_s: f64) -> Trial {
    let points = true_points(outcome);
    let end = points.last().map_or(0.0, |p| p.t);
    let final_max_angle_deg = points
        .iter()
        .filter(|p| p.t >= end - window_s)
        .map(|p| p.angle.abs())
        .fold(0.0, f64::max)
        .to_degrees();
    let max_abs_position = points.iter().map(|p| p.position.abs()).fold(0.0, f64::max);
    Trial {
        value,
        recovered: outcome.stop == StopCause::Requested
            && !points.is_empty()
            && final_max_angle_deg <= within_deg,
        stop: outcome.stop.name(),
        final_max_angle_deg,
        max_abs_position,
        max_abs_u: outcome.summary.max_abs_u,
        solve_times: outcome.mpc.as_ref().and_then(|m| m.compute),
        trajectory: points,
    }
}

/// The configuration of the region-of-attraction runs at saturation `u_max`: the plant at rest
/// upright, no steps and no kicks, the study's law and angle limit, the controller and the
/// actuator saturating at ±`u_max`.
///
/// # Errors
/// The derived configuration is invalid.
pub fn roa_config(
    base: &rig::Config,
    options: &RoaOptions,
    u_max: f64,
) -> Result<rig::Config, StudyError> {
    let mut c = config_for(base, options.plant)?;
    let s = &mut c.scenario;
    s.duration_s = options.duration_s;
    s.steps.clear();
    s.kicks.clear();
    s.square_amplitude = 0.0;
    s.initial_angle_deg = 0.0;
    s.initial_position = 0.0;
    c.controller.swing_up = false;
    c.controller.law = options.law;
    c.controller.angle_limit_deg = options.angle_limit_deg;
    c.controller.u_max = u_max;
    match options.plant {
        StudyPlant::Cart => c.plant.cart.command_limit = u_max,
        StudyPlant::Rotary => c.plant.rotary.voltage_limit_v = u_max,
    }
    c.validate()?;
    Ok(c)
}

/// The region of attraction for each saturation level: the largest initial angle recovered
/// (bisection over `scenario.initial_angle_deg`) and the largest kick (over `scenario.kicks`).
///
/// # Errors
/// Bad options, an invalid derived configuration or a run that does not boot.
pub fn roa(base: &rig::Config, options: &RoaOptions) -> Result<Vec<RoaRow>, StudyError> {
    options.check()?;
    let max_angle = options.max_angle_deg.min(options.angle_limit_deg - 0.5);
    let mut rows = Vec::new();
    for &u_max in &options.u_max {
        let config = roa_config(base, options, u_max)?;
        let angle = bisect(0.0, max_angle, options.angle_tolerance_deg, |deg| {
            let mut c = config.clone();
            c.scenario.initial_angle_deg = deg;
            let outcome = run(&c)?;
            Ok::<_, StudyError>(judge(
                &outcome,
                deg,
                options.recovered_within_deg,
                options.final_window_s,
            ))
        })?;
        let kick = if options.kicks {
            Some(bisect(
                0.0,
                options.max_kick_rad_s,
                options.kick_tolerance_rad_s,
                |dv| {
                    let mut c = config.clone();
                    c.scenario.kicks = vec![rig::Kick {
                        at_s: options.kick_at_s,
                        delta_rad_s: dv,
                    }];
                    let outcome = run(&c)?;
                    Ok::<_, StudyError>(judge(
                        &outcome,
                        dv,
                        options.recovered_within_deg,
                        options.final_window_s,
                    ))
                },
            )?)
        } else {
            None
        };
        rows.push(RoaRow { u_max, angle, kick });
    }
    Ok(rows)
}
