//! From an experiment's record to the rig's parameters (pure): the servo fit over the servo
//! stage, the swing fit over the free swing, and the signs.

use super::experiment::{Row, Stage};
use super::fit::{self, Estimate, FitError, ServoFit, ServoRecord, SwingFit, SwingRecord};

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
}

fn stage(rows: &[Row], which: Stage) -> Result<&[Row], AnalysisError> {
    let first = rows
        .iter()
        .position(|r| r.stage == which)
        .ok_or(AnalysisError::Missing(which))?;
    let len = rows[first..]
        .iter()
        .take_while(|r| r.stage == which)
        .count();
    Ok(&rows[first..first + len])
}

/// Analyse a whole experiment's record.
///
/// # Errors
/// A stage missing from the record, or a fit that fails.
pub fn analyse(
    rows: &[Row],
    sample_period_s: f64,
    gravity_m_s2: f64,
) -> Result<Identified, AnalysisError> {
    let servo_rows = stage(rows, Stage::Servo)?;
    let command: Vec<f64> = servo_rows.iter().map(|r| r.command).collect();
    let position: Vec<f64> = servo_rows.iter().map(|r| r.position).collect();
    let (mut servo, _) = fit::fit_servo(&ServoRecord {
        sample_period_s,
        command: &command,
        position: &position,
    })
    .map_err(AnalysisError::Servo)?;
    let position_sign = if servo.gain.value < 0.0 { -1.0 } else { 1.0 };
    servo.gain.value *= position_sign;
    servo.bias.value *= position_sign;

    let swing_rows = stage(rows, Stage::Swing)?;
    let angle: Vec<f64> = swing_rows.iter().map(|r| r.angle).collect();
    let swing = fit::fit_swing(&SwingRecord {
        sample_period_s,
        angle: &angle,
    })
    .map_err(AnalysisError::Swing)?;
    let length = fit::equivalent_length_m(swing.natural_frequency_hz, gravity_m_s2);
    let friction = Estimate {
        value: 2.0 * swing.decay_per_s.value,
        sigma: 2.0 * swing.decay_per_s.sigma,
    };

    // The pendulum's sign: the measured swing against the model's response to the measured
    // motion, over the excitation and the swing (θ̈ = (a − g·θ)/l − c·θ̇ about hanging).
    stage(rows, Stage::Excite)?;
    let window: Vec<&Row> = rows
        .iter()
        .skip_while(|r| r.stage != Stage::Excite)
        .collect();
    let angle_sign = pendulum_sign(
        &window,
        position_sign,
        swing.centre_rad,
        length.value,
        friction.value,
        sample_period_s,
        gravity_m_s2,
    );
    Ok(Identified {
        position_sign,
        angle_sign,
        servo,
        swing,
        length_m: length,
        pivot_friction_per_s: friction,
    })
}

/// +1 if the measured angle follows the model's response to the measured motion, −1 if it
/// mirrors it.
fn pendulum_sign(
    rows: &[&Row],
    position_sign: f64,
    centre: f64,
    length: f64,
    friction: f64,
    ts: f64,
    g: f64,
) -> f64 {
    let (mut theta, mut omega) = (0.0f64, 0.0f64);
    let mut correlation = 0.0;
    for j in 2..rows.len() {
        let x = |i: usize| position_sign * rows[i].position;
        let accel = (x(j) - 2.0 * x(j - 1) + x(j - 2)) / (ts * ts);
        // Semi-implicit Euler at the sample rate: stable for the swing's low frequency.
        omega += ts * ((accel - g * theta) / length - friction * omega);
        theta += ts * omega;
        correlation += theta * (rows[j].angle - centre);
    }
    if correlation < 0.0 { -1.0 } else { 1.0 }
}
