//! From an experiment's record to the rig's parameters (pure): the servo fit over the servo
//! stage, the swing fit over the free swing, the signs, and for the rotary arm what its DC
//! motor and its pendulum must be to respond so.

use std::f64::consts::TAU;
use std::ops::Range;

use nalgebra::{Complex, Matrix2, Vector2};

use super::experiment::{ExperimentSpec, Row, Stage};
use super::fit::{self, Estimate, FitError, ServoFit, ServoRecord, SwingFit, SwingRecord};

/// What the analysis takes as known about the mechanism.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Mechanism {
    /// A cart on a stiff velocity servo: the pendulum swings as a simple pendulum.
    Cart { gravity_m_s2: f64 },
    /// Document 001's arm on a DC motor driven by voltage.
    Rotary(RotaryKnown),
}

/// The constants of the rotary rig the analysis does not measure.
///
/// The record holds voltage and two angles, no current: the arm's first-order response gives
/// two numbers (its gain G = e/F and time constant τ = a/F), so its inertia a, the motor's
/// resistance R_m and K_t = K_m (the SI motor constants of an ideal DC motor are one) are
/// taken as known; the free swing gives one complex mode, so the coupling b and the gravity
/// torque d are taken as known and the pendulum's inertia and damping follow.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RotaryKnown {
    /// a = J_eq + M_p·r², the arm's inertia with the pendulum's mass at its end, kg·m².
    pub arm_inertia_kg_m2: f64,
    /// b = M_p·l_p·r, kg·m².
    pub coupling_kg_m2: f64,
    /// d = M_p·g·l_p, N·m.
    pub gravity_torque_n_m: f64,
    /// R_m, Ω.
    pub resistance_ohm: f64,
    /// M_p, kg (document 001's formula for J_p).
    pub pendulum_mass_kg: f64,
    /// l_p, m.
    pub pendulum_com_m: f64,
    /// g, m/s².
    pub gravity_m_s2: f64,
}

/// What the rotary arm's record says about its motor and pendulum.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct RotaryIdentified {
    /// e = K_t/R_m = a·G/τ, N·m/V.
    pub torque_per_volt: Estimate,
    /// K_t = R_m·e, N·m/A.
    pub torque_constant_n_m_a: Estimate,
    /// K_m (= K_t): the arm's speed per volt is 1/(K_m + R_m·B_r/K_t), V·s/rad.
    pub back_emf_v_s_rad: Estimate,
    /// B_r = a/τ − K_t·K_m/R_m, N·m·s/rad.
    pub arm_damping_n_m_s_rad: Estimate,
    /// c = J_p + M_p·l_p², the pendulum's inertia about its pivot, from the free swing of
    /// pendulum and arm together, kg·m².
    pub pendulum_inertia_about_pivot_kg_m2: Estimate,
    /// J_p = c − M_p·l_p² (the model's table value), kg·m².
    pub pendulum_inertia_kg_m2: Estimate,
    /// B_p, N·m·s/rad.
    pub pendulum_damping_n_m_s_rad: Estimate,
    /// √(d/c)/2π: the pendulum's natural frequency with the arm held, Hz.
    pub held_swing_hz: Estimate,
    /// Document 001's J_p = M_p·g·l_p/(4π²f²) at the held frequency, kg·m².
    pub document_pendulum_inertia_kg_m2: Estimate,
}

/// What identification found.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Identified {
    /// +1 if the position sensor counts the way a positive command moves the rig, else −1.
    pub position_sign: f64,
    /// +1 if the pendulum sensor counts the model's way (a positive acceleration of the cart
    /// or arm swings the hanging pendulum to positive angles), else −1.
    pub angle_sign: f64,
    /// The servo: time constant, gain (as the position sensor counts it, made positive), bias
    /// (in the model's direction), dead time.
    pub servo: ServoFit,
    /// The free swing.
    pub swing: SwingFit,
    /// Equivalent length of the pendulum (m): g/ω², ω the swing's natural angular frequency.
    pub length_m: Estimate,
    /// Viscous pivot friction c (1/s, θ̈ gets −c·θ̇): twice the swing's decay rate.
    pub pivot_friction_per_s: Estimate,
    /// The rotary arm's motor and pendulum (`None` for the cart).
    pub rotary: Option<RotaryIdentified>,
}

/// Why a record could not be analysed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AnalysisError {
    #[error("the servo fit: {0}")]
    Servo(FitError),
    #[error("the swing fit: {0}")]
    Swing(FitError),
    #[error("the record has no {0:?} stage: the experiment ended before it")]
    Missing(Stage),
    #[error(
        "the rotary arm's record gives no physical motor or pendulum: {what} = {value:.4e} \
         (expected a finite number > 0; check the known constants of the model)"
    )]
    Unphysical { what: &'static str, value: f64 },
}

/// Where stage `which` lies in `rows`.
fn stage(rows: &[Row], which: Stage) -> Result<Range<usize>, AnalysisError> {
    let first = rows
        .iter()
        .position(|r| r.stage == which)
        .ok_or(AnalysisError::Missing(which))?;
    let len = rows[first..]
        .iter()
        .take_while(|r| r.stage == which)
        .count();
    Ok(first..first + len)
}

/// The rows whose values are of their own instant: fresh, after a fresh one. After a cycle
/// in which a sensor did not answer (its value held), the next cycle's first answer may be
/// the late one of the cycle before, taken as this cycle's: a CiA 406 transmit PDO carries
/// no SYNC counter to tell.
pub fn trusted(rows: &[Row]) -> Vec<bool> {
    (0..rows.len())
        .map(|j| rows[j].fresh && (j == 0 || rows[j - 1].fresh))
        .collect()
}

/// Analyse a whole experiment's record, run as `spec` describes on `mechanism`.
///
/// # Errors
/// A stage missing from the record, a fit that fails, or (rotary) constants that give no
/// positive motor torque or pendulum inertia.
pub fn analyse(
    rows: &[Row],
    spec: &ExperimentSpec,
    mechanism: &Mechanism,
) -> Result<Identified, AnalysisError> {
    let sample_period_s = spec.sample_period_s;
    let trusted = trusted(rows);
    let servo_range = stage(rows, Stage::Servo)?;
    let servo_rows = &rows[servo_range.clone()];
    let command: Vec<f64> = servo_rows.iter().map(|r| r.command).collect();
    let position: Vec<f64> = servo_rows.iter().map(|r| r.position).collect();
    let reaction: Vec<f64> = servo_rows.iter().map(|r| r.angle).collect();
    let times: Vec<f64> = servo_rows.iter().map(|r| r.time_s).collect();
    let (mut servo, _) = fit::fit_servo(&ServoRecord {
        sample_period_s,
        times_s: Some(&times),
        max_time_constant_s: spec.max_time_constant_s(),
        command: &command,
        position: &position,
        reaction: match mechanism {
            Mechanism::Cart { .. } => None,
            Mechanism::Rotary(_) => Some(&reaction),
        },
        trusted: Some(&trusted[servo_range]),
    })
    .map_err(AnalysisError::Servo)?;
    let position_sign = if servo.gain.value < 0.0 { -1.0 } else { 1.0 };
    servo.gain.value *= position_sign;
    servo.bias.value *= position_sign;

    // The swing needs no command: its untrusted samples simply leave the record.
    let swing_range = stage(rows, Stage::Swing)?;
    let swing_rows: Vec<&Row> = rows[swing_range.clone()]
        .iter()
        .zip(&trusted[swing_range])
        .filter_map(|(r, &ok)| ok.then_some(r))
        .collect();
    let angle: Vec<f64> = swing_rows.iter().map(|r| r.angle).collect();
    let swing_times: Vec<f64> = swing_rows.iter().map(|r| r.time_s).collect();
    let swing = fit::fit_swing(&SwingRecord {
        sample_period_s,
        times_s: Some(&swing_times),
        angle: &angle,
    })
    .map_err(AnalysisError::Swing)?;
    let gravity_m_s2 = match mechanism {
        Mechanism::Cart { gravity_m_s2 } => *gravity_m_s2,
        Mechanism::Rotary(k) => k.gravity_m_s2,
    };
    let length = fit::equivalent_length_m(swing.natural_frequency_hz, gravity_m_s2);
    let friction = Estimate {
        value: 2.0 * swing.decay_per_s.value,
        sigma: 2.0 * swing.decay_per_s.sigma,
    };
    let rotary = match mechanism {
        Mechanism::Cart { .. } => None,
        Mechanism::Rotary(known) => Some(rotary(known, &servo, &swing)?),
    };
    // The hanging pendulum's response to the position's acceleration a, linearised:
    // θ̈ = h·a − ω²·θ − c·θ̇ (the cart: h = 1/l, ω² = g/l; the arm: h = −b/c, ω² = d/c).
    let response = match (mechanism, &rotary) {
        (Mechanism::Rotary(known), Some(r)) => {
            let c = r.pendulum_inertia_about_pivot_kg_m2.value;
            PendulumResponse {
                per_acceleration: -known.coupling_kg_m2 / c,
                natural_squared: known.gravity_torque_n_m / c,
                friction_per_s: r.pendulum_damping_n_m_s_rad.value / c,
            }
        }
        _ => PendulumResponse {
            per_acceleration: 1.0 / length.value,
            natural_squared: gravity_m_s2 / length.value,
            friction_per_s: friction.value,
        },
    };

    // The pendulum's sign: the measured swing against the model's response to the measured
    // motion, over the excitation and what follows it.
    let excite = stage(rows, Stage::Excite)?;
    let angle_sign = pendulum_sign(
        &rows[excite.start..],
        &trusted[excite.start..],
        position_sign,
        swing.centre_rad,
        &response,
    );
    Ok(Identified {
        position_sign,
        angle_sign,
        servo,
        swing,
        length_m: length,
        pivot_friction_per_s: friction,
        rotary,
    })
}

/// The linearised hanging pendulum driven by the position's acceleration.
struct PendulumResponse {
    per_acceleration: f64,
    natural_squared: f64,
    friction_per_s: f64,
}

/// The rotary arm's motor from its first-order response, and its pendulum from the free swing
/// of pendulum and (unpowered) arm together.
///
/// The arm `a·θ̈ + b·β̈ = e·V − F·θ̇` and the hanging pendulum `c·β̈ + b·θ̈ + B_p·β̇ + d·β = 0`
/// (β from hanging) swing together, at V = 0, in a mode `s` that solves
/// `c·s² + B_p·s = b²·s³/(a·s + F) − d`: one complex equation, two real unknowns c and B_p.
fn rotary(
    known: &RotaryKnown,
    servo: &ServoFit,
    swing: &SwingFit,
) -> Result<RotaryIdentified, AnalysisError> {
    let a = known.arm_inertia_kg_m2;
    let r = known.resistance_ohm;
    let (gain, tau) = (servo.gain, servo.time_constant_s);
    let relative = |e: Estimate| e.sigma / e.value;
    let torque_per_volt = a * gain.value / tau.value;
    let e_sigma = torque_per_volt * relative(gain).hypot(relative(tau));
    let total_damping = a / tau.value;
    let kt = r * torque_per_volt;
    let damping = total_damping - kt * kt / r;
    // B_r = a/τ − R·(a·G/τ)²: its derivatives in τ and G, the two taken as independent.
    let d_tau = -a / (tau.value * tau.value) + 2.0 * kt * kt / (r * tau.value);
    let d_gain = -2.0 * kt * a / tau.value;
    let damping_sigma = (d_tau * tau.sigma).hypot(d_gain * gain.sigma);
    for (what, value) in [("e = a·G/τ", torque_per_volt), ("F = a/τ", total_damping)] {
        if !(value.is_finite() && value > 0.0) {
            return Err(AnalysisError::Unphysical { what, value });
        }
    }
    let ratio = fit::period_ratio(swing.rms_amplitude_rad);
    let mode = |w_hz: f64| {
        let s = Complex::new(-swing.decay_per_s.value, TAU * w_hz * ratio);
        pendulum_from_mode(known, total_damping, s)
    };
    let w_hz = swing.damped_frequency_hz;
    let (c, bp) = mode(w_hz.value);
    let step = w_hz.sigma.max(1e-9 * w_hz.value);
    let (c_up, bp_up) = mode(w_hz.value + step);
    let c_sigma = ((c_up - c) / step * w_hz.sigma).abs();
    let bp_sigma = ((bp_up - bp) / step * w_hz.sigma).abs();
    if !(c.is_finite() && c > 0.0) {
        return Err(AnalysisError::Unphysical {
            what: "c = J_p + M_p·l_p²",
            value: c,
        });
    }
    let d = known.gravity_torque_n_m;
    let held_hz = (d / c).sqrt() / TAU;
    let held = Estimate {
        value: held_hz,
        sigma: held_hz * c_sigma / (2.0 * c),
    };
    let point = known.pendulum_mass_kg * known.pendulum_com_m.powi(2);
    Ok(RotaryIdentified {
        torque_per_volt: Estimate {
            value: torque_per_volt,
            sigma: e_sigma,
        },
        torque_constant_n_m_a: Estimate {
            value: kt,
            sigma: r * e_sigma,
        },
        back_emf_v_s_rad: Estimate {
            value: kt,
            sigma: r * e_sigma,
        },
        arm_damping_n_m_s_rad: Estimate {
            value: damping,
            sigma: damping_sigma,
        },
        pendulum_inertia_about_pivot_kg_m2: Estimate {
            value: c,
            sigma: c_sigma,
        },
        pendulum_inertia_kg_m2: Estimate {
            value: c - point,
            sigma: c_sigma,
        },
        pendulum_damping_n_m_s_rad: Estimate {
            value: bp,
            sigma: bp_sigma,
        },
        held_swing_hz: held,
        document_pendulum_inertia_kg_m2: fit::pendulum_inertia_kg_m2(
            held,
            known.pendulum_mass_kg,
            known.gravity_m_s2,
            known.pendulum_com_m,
        ),
    })
}

/// The pendulum's inertia about its pivot c and damping B_p that put the free swing's mode at
/// `s`, the arm's total damping being `arm_damping`.
fn pendulum_from_mode(known: &RotaryKnown, arm_damping: f64, s: Complex<f64>) -> (f64, f64) {
    let (a, b, d) = (
        known.arm_inertia_kg_m2,
        known.coupling_kg_m2,
        known.gravity_torque_n_m,
    );
    let rhs = s * s * s * (b * b) / (s * a + arm_damping) - d;
    let s2 = s * s;
    let m = Matrix2::new(s2.re, s.re, s2.im, s.im);
    match m.lu().solve(&Vector2::new(rhs.re, rhs.im)) {
        Some(x) => (x[0], x[1]),
        None => (f64::NAN, f64::NAN),
    }
}

/// +1 if the measured angle follows the model's response to the measured motion, −1 if it
/// mirrors it.
fn pendulum_sign(
    rows: &[Row],
    trusted: &[bool],
    position_sign: f64,
    centre: f64,
    response: &PendulumResponse,
) -> f64 {
    let (mut theta, mut omega) = (0.0f64, 0.0f64);
    let mut correlation = 0.0;
    for j in 2..rows.len() {
        // The cart's acceleration on the instants the rows were sampled at (late and skipped
        // cycles stretch the intervals; a swing simulated on the nominal grid drifts in phase).
        let x = |i: usize| position_sign * rows[i].position;
        let h1 = rows[j - 1].time_s - rows[j - 2].time_s;
        let h2 = rows[j].time_s - rows[j - 1].time_s;
        if !(h1 > 0.0 && h2 > 0.0) {
            continue;
        }
        // A held value and the jump after it are no acceleration of the cart.
        let known = trusted[j] && trusted[j - 1] && trusted[j - 2];
        let accel = if known {
            2.0 * ((x(j) - x(j - 1)) / h2 - (x(j - 1) - x(j - 2)) / h1) / (h1 + h2)
        } else {
            0.0
        };
        // Semi-implicit Euler over each interval: stable for the swing's low frequency.
        omega += h2
            * (response.per_acceleration * accel
                - response.natural_squared * theta
                - response.friction_per_s * omega);
        theta += h2 * omega;
        if trusted[j] {
            correlation += theta * (rows[j].angle - centre);
        }
    }
    if correlation < 0.0 { -1.0 } else { 1.0 }
}
