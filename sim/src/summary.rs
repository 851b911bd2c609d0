//! Figures of merit of a closed-loop run (pure: a time series in, numbers out).
//!
//! The same figures the source documents read off their plots: settling time of the reference
//! step (2 % band), overshoot, peak command, time in saturation, RMS pendulum angle once settled
//! and the final position error.

use serde::Serialize;

/// One sample of a run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Time, in s.
    pub t: f64,
    /// Cart position (m) or arm angle (rad).
    pub position: f64,
    /// Pendulum angle from upright, in rad.
    pub angle: f64,
    /// Position reference.
    pub reference: f64,
    /// Command.
    pub u: f64,
    /// The command was saturated.
    pub saturated: bool,
}

/// The figures of a run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunSummary {
    /// Samples considered.
    pub samples: usize,
    /// Duration covered, in s.
    pub duration_s: f64,
    /// Time of the last reference step, in s (None: no step).
    pub step_time_s: Option<f64>,
    /// Size of the last reference step.
    pub step_size: Option<f64>,
    /// 2 % settling time after the step, in s (None: never settled).
    pub settling_time_s: Option<f64>,
    /// Overshoot of the step response, in % of the step.
    pub overshoot_percent: Option<f64>,
    /// Peak |u|.
    pub max_abs_u: f64,
    /// Time spent with a saturated command, in s.
    pub saturated_s: f64,
    /// RMS pendulum angle after settling, in degrees.
    pub rms_angle_deg: f64,
    /// Peak |pendulum angle| after settling, in degrees.
    pub max_abs_angle_deg: f64,
    /// Peak-to-peak position after settling.
    pub position_range: f64,
    /// Position minus reference at the end.
    pub final_error: f64,
}

/// Compute the figures of a run sampled every `period_s`.
///
/// "After settling" means after the step has settled when there is a step, otherwise the second
/// half of the run.
pub fn summarize(samples: &[Sample], period_s: f64) -> RunSummary {
    let Some(last) = samples.last() else {
        return RunSummary {
            samples: 0,
            duration_s: 0.0,
            step_time_s: None,
            step_size: None,
            settling_time_s: None,
            overshoot_percent: None,
            max_abs_u: 0.0,
            saturated_s: 0.0,
            rms_angle_deg: 0.0,
            max_abs_angle_deg: 0.0,
            position_range: 0.0,
            final_error: 0.0,
        };
    };
    let first = samples[0];
    // The last change of the reference is the step whose response is measured.
    let step_index = (1..samples.len())
        .rev()
        .find(|&i| samples[i].reference != samples[i - 1].reference);
    let step = step_index.map(|i| {
        (
            i,
            samples[i].t,
            samples[i].reference - samples[i - 1].reference,
        )
    });

    let mut settling_time_s = None;
    let mut overshoot_percent = None;
    if let Some((i, t_step, size)) = step {
        let target = samples[i].reference;
        let band = 0.02 * size.abs();
        // Settled from the first sample after which the error never leaves the band.
        let mut settled_from = None;
        for (j, s) in samples.iter().enumerate().skip(i).rev() {
            if (s.position - target).abs() > band {
                break;
            }
            settled_from = Some(j);
        }
        settling_time_s = settled_from.map(|j| samples[j].t - t_step);
        let peak = samples[i..]
            .iter()
            .map(|s| (s.position - target) * size.signum())
            .fold(f64::NEG_INFINITY, f64::max);
        overshoot_percent = Some((peak.max(0.0) / size.abs()) * 100.0);
    }

    let settled_t = match (step, settling_time_s) {
        (Some((_, t_step, _)), Some(ts)) => t_step + ts,
        (Some(_), None) => last.t,
        (None, _) => first.t + 0.5 * (last.t - first.t),
    };
    let settled: Vec<&Sample> = samples.iter().filter(|s| s.t >= settled_t).collect();
    let rms_angle_deg = if settled.is_empty() {
        0.0
    } else {
        (settled.iter().map(|s| s.angle * s.angle).sum::<f64>() / settled.len() as f64)
            .sqrt()
            .to_degrees()
    };
    let max_abs_angle_deg = settled
        .iter()
        .map(|s| s.angle.abs())
        .fold(0.0, f64::max)
        .to_degrees();
    let (lo, hi) = settled
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), s| {
            (lo.min(s.position), hi.max(s.position))
        });
    RunSummary {
        samples: samples.len(),
        duration_s: last.t - first.t,
        step_time_s: step.map(|(_, t, _)| t),
        step_size: step.map(|(_, _, size)| size),
        settling_time_s,
        overshoot_percent,
        max_abs_u: samples.iter().map(|s| s.u.abs()).fold(0.0, f64::max),
        saturated_s: samples.iter().filter(|s| s.saturated).count() as f64 * period_s,
        rms_angle_deg,
        max_abs_angle_deg,
        position_range: if settled.is_empty() { 0.0 } else { hi - lo },
        final_error: last.position - last.reference,
    }
}

impl std::fmt::Display for RunSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let opt = |v: Option<f64>, unit: &str| match v {
            Some(v) => format!("{v:.3}{unit}"),
            None => "—".to_string(),
        };
        writeln!(
            f,
            "duration            {:.2} s ({} cycles)",
            self.duration_s, self.samples
        )?;
        writeln!(
            f,
            "reference step      {} at {}",
            opt(self.step_size, ""),
            opt(self.step_time_s, " s")
        )?;
        writeln!(f, "settling time (2 %) {}", opt(self.settling_time_s, " s"))?;
        writeln!(
            f,
            "overshoot           {}",
            opt(self.overshoot_percent, " %")
        )?;
        writeln!(f, "max |u|             {:.4}", self.max_abs_u)?;
        writeln!(f, "time in saturation  {:.3} s", self.saturated_s)?;
        writeln!(f, "RMS angle (settled) {:.4}°", self.rms_angle_deg)?;
        writeln!(f, "max |angle| (sett.) {:.4}°", self.max_abs_angle_deg)?;
        writeln!(f, "position range      {:.6}", self.position_range)?;
        write!(f, "final error         {:.6}", self.final_error)
    }
}

#[cfg(test)]
mod test {
    use super::*;

    /// A first-order step response x = r·(1 − e^(−t/τ)) from t = 1 s, with τ = 0.5 s.
    fn first_order() -> Vec<Sample> {
        (0..1000)
            .map(|k| {
                let t = k as f64 * 0.01;
                let (r, x) = if t < 1.0 {
                    (0.0, 0.0)
                } else {
                    (0.1, 0.1 * (1.0 - (-(t - 1.0) / 0.5).exp()))
                };
                Sample {
                    t,
                    position: x,
                    angle: 0.0,
                    reference: r,
                    u: if t < 1.0 { 0.0 } else { 2.0 },
                    saturated: false,
                }
            })
            .collect()
    }

    #[test]
    fn first_order_settles_in_four_time_constants() {
        let s = summarize(&first_order(), 0.01);
        assert_eq!(s.step_time_s, Some(1.0));
        assert!((s.step_size.unwrap() - 0.1).abs() < 1e-12);
        // e^(−t/τ) = 0.02 at t = τ·ln 50 = 1.956 s; the first sample inside is at 1.96 s.
        let ts = s.settling_time_s.unwrap();
        assert!((ts - 1.96).abs() < 0.011, "{ts}");
        assert_eq!(s.overshoot_percent, Some(0.0));
        assert_eq!(s.max_abs_u, 2.0);
        assert!(s.final_error.abs() < 1e-5);
    }

    #[test]
    fn rms_angle_and_saturation() {
        let samples: Vec<Sample> = (0..400)
            .map(|k| Sample {
                t: k as f64 * 0.01,
                position: 0.0,
                angle: if k % 2 == 0 { 0.01 } else { -0.01 },
                reference: 0.0,
                u: 0.0,
                saturated: k < 20,
            })
            .collect();
        let s = summarize(&samples, 0.01);
        assert!((s.rms_angle_deg - 0.01f64.to_degrees()).abs() < 1e-9);
        assert!((s.saturated_s - 0.2).abs() < 1e-12);
        assert_eq!(s.settling_time_s, None);
    }
}
