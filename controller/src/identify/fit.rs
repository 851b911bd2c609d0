//! The fits behind `controller identify`: a first-order servo with dead time from a position
//! record (with the pendulum's reaction on it, for the rotary arm), and a damped pendulum
//! swing from an angle record (pure numerics).
//!
//! Both are output-error fits: the model is simulated from the recorded command (or from its
//! initial condition) and compared with the measured samples, so encoder quantisation and noise
//! stay in the residual instead of biasing the estimate as they would in an equation-error fit
//! on differentiated signals. The parameters that enter the model nonlinearly (time constant
//! and dead time; frequency and decay) are searched on a shrinking grid; the others (gain, bias,
//! initial state; amplitudes and offset) are solved by linear least squares at each point. Each
//! estimate carries its standard deviation from the residuals, through the Jacobian of the
//! whole model at the optimum.

use std::f64::consts::{PI, TAU};
use std::fmt;

use nalgebra::{DMatrix, DVector};

/// An estimate and its standard deviation (1σ).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Estimate {
    pub value: f64,
    pub sigma: f64,
}

impl Estimate {
    /// Whether `other` lies more than `k` standard deviations away.
    pub fn differs_from(self, other: f64, k: f64) -> bool {
        (self.value - other).abs() > k * self.sigma
    }
}

impl fmt::Display for Estimate {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:.6} ± {:.6}", self.value, self.sigma)
    }
}

/// Why a record could not be fitted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FitError {
    #[error("{got} samples: the fit needs at least {need}")]
    TooShort { got: usize, need: usize },
    #[error("the record holds a non-finite value at sample {at}")]
    NotFinite { at: usize },
    #[error("sample {sample} is taken at {at_s} s, not after the one before it ({previous_s} s)")]
    TimeNotIncreasing {
        sample: usize,
        at_s: f64,
        previous_s: f64,
    },
    #[error("the command never changes: nothing excites the servo")]
    NoExcitation,
    #[error("the response does not move: the {what} stays within {span:.3e} of its start")]
    NoResponse { what: &'static str, span: f64 },
    #[error("the fit is degenerate (the model's parameters cannot be told apart from this record)")]
    Degenerate,
}

/// A servo record: the command computed in each cycle and the position sampled at its start.
///
/// `command[k]` is the command the cycle starting at `t_k` computed; the drive applies it some
/// dead time later (one whole sample in cyclic synchronous mode, a fraction in profile
/// velocity). `position[k]` is the position sampled at `t_k`. The dead time counts in samples
/// of the record's own grid: `d = (m + f)·Ts` applies `command[k]` at `t_{k+m}` plus `f` of the
/// interval that follows, which is exactly when a drive in cyclic synchronous mode applies it
/// however late the SYNCs come.
#[derive(Debug, Clone, Copy)]
pub struct ServoRecord<'a> {
    /// The nominal sample period Ts, in s.
    pub sample_period_s: f64,
    /// The sampling instants `t_k` in s (the cycles' SYNCs, any origin), where they are known;
    /// `k·Ts` without. A grid that strays by a fraction of a sample from `k·Ts` (a loaded host
    /// sends its SYNCs late) is seen by a fit on `k·Ts` as a servo that lags more or less.
    pub times_s: Option<&'a [f64]>,
    /// The largest time constant the fit searches, in s.
    pub max_time_constant_s: f64,
    pub command: &'a [f64],
    pub position: &'a [f64],
    /// The pendulum's angle at the same samples, when its reaction moves the position (the
    /// rotary arm, `a·θ̈ + b·β̈ = e·V − F·θ̇`): the model gets `h·(β − L_T[β])`, L_T the servo's
    /// own first-order lag, h (= −b/a in the model's signs) fitted with the others.
    pub reaction: Option<&'a [f64]>,
    /// Which samples the fit may trust, where some may not be of their instant (a sensor's
    /// answer that came a cycle late leaves a held value at one instant and its own at the
    /// next): the others still drive the model with their commands but weigh nothing in the
    /// fit. `None`: all.
    pub trusted: Option<&'a [bool]>,
}

/// A first-order servo with dead time: `T·v̇ + v = K·u(t − d) + b`, `ẋ = v`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ServoFit {
    /// T, in s.
    pub time_constant_s: Estimate,
    /// K, in position units per second per unit of command.
    pub gain: Estimate,
    /// b, in position units per second.
    pub bias: Estimate,
    /// d, in s.
    pub dead_time_s: Estimate,
    /// h, the pendulum's reaction on the position per radian (with a `reaction` record).
    pub reaction: Option<Estimate>,
    /// RMS of the position residual.
    pub residual_rms: f64,
    pub samples: usize,
}

impl ServoFit {
    /// The model's position at every sample of `record`, from the fitted initial state.
    pub fn predict(&self, record: &ServoRecord, initial: (f64, f64)) -> Vec<f64> {
        let basis = servo_basis(record, self.time_constant_s.value, self.dead_time_s.value);
        let mut theta = vec![self.gain.value, self.bias.value, initial.0, initial.1];
        theta.extend(self.reaction.map(|h| h.value));
        combine(&basis, &theta)
    }
}

const SERVO_MIN_SAMPLES: usize = 20;

/// Fit a first-order servo with dead time to `record`.
///
/// # Errors
/// A record too short, with non-finite values, a command that never changes, a position that
/// never moves, or one that cannot tell the parameters apart.
pub fn fit_servo(record: &ServoRecord) -> Result<(ServoFit, (f64, f64)), FitError> {
    let n = record.position.len().min(record.command.len());
    if n < SERVO_MIN_SAMPLES {
        return Err(FitError::TooShort {
            got: n,
            need: SERVO_MIN_SAMPLES,
        });
    }
    if let Some(angle) = record.reaction {
        if angle.len() < n {
            return Err(FitError::TooShort {
                got: angle.len(),
                need: n,
            });
        }
    }
    if let Some(times) = record.times_s {
        check_times(times, n)?;
    }
    if let Some(trusted) = record.trusted
        && trusted.len() < n
    {
        return Err(FitError::TooShort {
            got: trusted.len(),
            need: n,
        });
    }
    let keep: Vec<usize> = (0..n)
        .filter(|&j| record.trusted.is_none_or(|t| t[j]))
        .collect();
    if keep.len() < SERVO_MIN_SAMPLES {
        return Err(FitError::TooShort {
            got: keep.len(),
            need: SERVO_MIN_SAMPLES,
        });
    }
    let record = ServoRecord {
        sample_period_s: record.sample_period_s,
        times_s: record.times_s.map(|t| &t[..n]),
        max_time_constant_s: record.max_time_constant_s,
        command: &record.command[..n],
        position: &record.position[..n],
        reaction: record.reaction.map(|a| &a[..n]),
        trusted: record.trusted.map(|t| &t[..n]),
    };
    check_finite(record.command)?;
    check_finite(record.position)?;
    if let Some(angle) = record.reaction {
        check_finite(angle)?;
    }
    let (lo, hi) = min_max(record.command);
    if hi - lo <= 0.0 {
        return Err(FitError::NoExcitation);
    }
    let (plo, phi) = min_max(record.position);
    if phi - plo <= 0.0 {
        return Err(FitError::NoResponse {
            what: "position",
            span: phi - plo,
        });
    }
    let ts = record.sample_period_s;
    let cost = |t: f64, d: f64| servo_linear(&record, &keep, t, d).map(|(_, rss)| rss);
    // T from a tenth of a sample to the record's largest, log-spaced; d from 0 to 3 samples.
    let log_range = ((ts / 10.0).ln(), record.max_time_constant_s.max(ts).ln());
    let dead_range = (0.0, 3.0 * ts);
    let (mut t, mut d) = grid_search(
        |lt, d| cost(lt.exp(), d),
        log_range,
        dead_range,
        (25, 13),
        6,
    )
    .ok_or(FitError::Degenerate)?;
    // The grid can settle beside a long valley where T and d trade off (the rotary arm's slow
    // lag): a compass search from its best point walks along it.
    (t, d) = polish(
        |lt, d| cost(lt.exp(), d),
        (t, d),
        (1e-3, ts * 1e-2),
        dead_range,
    );
    t = t.exp();
    d = d.max(0.0);
    let (theta, rss) = servo_linear(&record, &keep, t, d).ok_or(FitError::Degenerate)?;
    let residuals = |p: &[f64]| -> Vec<f64> {
        let basis = servo_basis(&record, p[0], p[1]);
        let model = combine(&basis, &p[2..]);
        keep.iter()
            .map(|&j| record.position[j] - model[j])
            .collect()
    };
    let n = keep.len();
    let mut params = vec![t, d];
    params.extend(&theta);
    let mut steps = vec![t * 1e-4, ts * 1e-4, theta[0].abs().max(1e-9) * 1e-4];
    steps.resize(params.len(), 1e-7);
    let sigma = standard_deviations(&residuals, &params, &steps, rss, n)?;
    let fit = ServoFit {
        time_constant_s: Estimate {
            value: t,
            sigma: sigma[0],
        },
        dead_time_s: Estimate {
            value: d,
            sigma: sigma[1],
        },
        gain: Estimate {
            value: theta[0],
            sigma: sigma[2],
        },
        bias: Estimate {
            value: theta[1],
            sigma: sigma[3],
        },
        reaction: record.reaction.map(|_| Estimate {
            value: theta[4],
            sigma: sigma[6],
        }),
        residual_rms: (rss / n as f64).sqrt(),
        samples: n,
    };
    Ok((fit, (theta[2], theta[3])))
}

/// `Σ θᵢ·basisᵢ` at every sample.
fn combine(basis: &[Vec<f64>], theta: &[f64]) -> Vec<f64> {
    let n = basis.first().map_or(0, Vec::len);
    (0..n)
        .map(|j| {
            basis
                .iter()
                .zip(theta)
                .fold(0.0, |sum, (column, th)| sum + th * column[j])
        })
        .collect()
}

/// The basis responses of the servo model at the samples: to the command (gain 1), to a
/// constant input of 1 (bias), to the initial position (1), to the initial velocity, and with
/// a reaction record to the pendulum's angle.
fn servo_basis(record: &ServoRecord, t: f64, d: f64) -> Vec<Vec<f64>> {
    let n = record.position.len();
    let ts = record.sample_period_s;
    let whole = (d / ts).floor();
    let m = whole as isize;
    let f = (d / ts - whole).clamp(0.0, 1.0);
    let u = |k: isize| record.command[k.clamp(0, n as isize - 1) as usize];
    // Each sample splits at the switch of the command: the old one for f·h, then the new one
    // (h the interval to the next sample).
    let nominal = Interval::new(ts, f, t);
    let interval = |j: usize| match record.times_s {
        Some(times) => Interval::new(times[j + 1] - times[j], f, t),
        None => nominal,
    };
    let mut out = [vec![0.0; n], vec![0.0; n], vec![1.0; n], vec![0.0; n]];
    // The lag's decay over each interval, for the velocity and reaction columns.
    let mut decays = Vec::with_capacity(n);
    let (mut x, mut v) = (0.0, 0.0);
    let (mut xb, mut vb) = (0.0, 0.0);
    let mut decay = 1.0;
    #[allow(clippy::needless_range_loop)] // four outputs per sample
    for j in 0..n {
        out[0][j] = x;
        out[1][j] = xb;
        out[3][j] = t * (1.0 - decay);
        if j + 1 == n {
            break;
        }
        let step = interval(j);
        decay *= step.decay;
        decays.push(step.decay);
        let k = j as isize - m;
        for (lag, w) in step.parts.iter().zip([u(k - 1), u(k)]) {
            (x, v) = lag.step(x, v, w);
            (xb, vb) = lag.step(xb, vb, 1.0);
        }
    }
    let mut out = Vec::from(out);
    if let Some(angle) = record.reaction {
        // β − L_T[β], the lag started at rest on the first sample (β held over each sample).
        let mut lagged = angle[0];
        out.push(
            angle
                .iter()
                .enumerate()
                .map(|(j, &b)| {
                    let high = b - lagged;
                    let decay = decays.get(j).copied().unwrap_or(nominal.decay);
                    lagged = b + (lagged - b) * decay;
                    high
                })
                .collect(),
        );
    }
    out
}

/// One interval between samples: the lag over its two parts (before and after the command
/// switches) and over the whole.
#[derive(Clone, Copy)]
struct Interval {
    parts: [Lag; 2],
    decay: f64,
}

impl Interval {
    fn new(h: f64, switch_fraction: f64, t: f64) -> Interval {
        Interval {
            parts: [
                Lag::new(switch_fraction * h, t),
                Lag::new((1.0 - switch_fraction) * h, t),
            ],
            decay: (-h / t).exp(),
        }
    }
}

/// The exact step of `T·v̇ + v = w`, `ẋ = v` over a fixed `h` with `w` constant.
#[derive(Clone, Copy)]
struct Lag {
    h: f64,
    t: f64,
    decay: f64,
}

impl Lag {
    fn new(h: f64, t: f64) -> Lag {
        Lag {
            h,
            t,
            decay: (-h / t).exp(),
        }
    }

    fn step(&self, x: f64, v: f64, w: f64) -> (f64, f64) {
        (
            x + w * self.h + (v - w) * self.t * (1.0 - self.decay),
            w + (v - w) * self.decay,
        )
    }
}

/// The linear parameters (K, b, x0, v0) at (T, d), and the residual sum of squares.
/// The linear parameters at `t`, `d` and their residual sum of squares, over the samples
/// `keep`.
fn servo_linear(record: &ServoRecord, keep: &[usize], t: f64, d: f64) -> Option<(Vec<f64>, f64)> {
    let kept = |column: &[f64]| -> Vec<f64> { keep.iter().map(|&j| column[j]).collect() };
    let basis: Vec<Vec<f64>> = servo_basis(record, t, d)
        .iter()
        .map(|column| kept(column))
        .collect();
    least_squares(&basis, &kept(record.position))
}

/// A damped swing record: the angle sampled every `sample_period_s`, or at `times_s`.
#[derive(Debug, Clone, Copy)]
pub struct SwingRecord<'a> {
    pub sample_period_s: f64,
    /// The sampling instants in s (any origin), where they are known; `k·Ts` without. On a
    /// host that skips late cycles, `k·Ts` runs slow against the swing, which then reads as
    /// faster than it is.
    pub times_s: Option<&'a [f64]>,
    pub angle: &'a [f64],
}

impl SwingRecord<'_> {
    /// Each sample's instant from the first, in s.
    fn time(&self) -> Vec<f64> {
        let n = self.angle.len();
        match self.times_s {
            Some(times) => times[..n].iter().map(|t| t - times[0]).collect(),
            None => (0..n).map(|j| j as f64 * self.sample_period_s).collect(),
        }
    }
}

/// A damped swing `θ(t) = e^{−σt}·(A·cos ωt + B·sin ωt) + c` and what follows from it.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct SwingFit {
    /// ω/2π of the fitted oscillation, in Hz.
    pub damped_frequency_hz: Estimate,
    /// σ, in 1/s.
    pub decay_per_s: Estimate,
    /// The small-amplitude natural frequency √(ω₀² + σ²)/2π, ω₀ corrected for the swing's
    /// finite amplitude, in Hz.
    pub natural_frequency_hz: Estimate,
    /// Amplitude at the start of the record, in rad.
    pub amplitude_rad: f64,
    /// RMS amplitude over the record, the one the finite-amplitude correction used.
    pub rms_amplitude_rad: f64,
    /// The angle the swing centres on, in rad.
    pub centre_rad: f64,
    /// RMS of the angle residual.
    pub residual_rms: f64,
    pub samples: usize,
}

const SWING_MIN_SAMPLES: usize = 40;

/// Fit a damped swing to `record`.
///
/// # Errors
/// A record too short or non-finite, or an angle that does not swing (fewer than two zero
/// crossings around its mean).
pub fn fit_swing(record: &SwingRecord) -> Result<SwingFit, FitError> {
    let n = record.angle.len();
    if n < SWING_MIN_SAMPLES {
        return Err(FitError::TooShort {
            got: n,
            need: SWING_MIN_SAMPLES,
        });
    }
    check_finite(record.angle)?;
    let ts = record.sample_period_s;
    if let Some(times) = record.times_s {
        check_times(times, n)?;
    }
    let time = record.time();
    let mean = record.angle.iter().sum::<f64>() / n as f64;
    let crossings = mean_crossings(record.angle, mean, &time);
    if crossings.len() < 3 {
        let (lo, hi) = min_max(record.angle);
        return Err(FitError::NoResponse {
            what: "angle (it does not swing)",
            span: hi - lo,
        });
    }
    let half_periods = (crossings.len() - 1) as f64;
    let guess_hz = half_periods / (2.0 * (crossings[crossings.len() - 1] - crossings[0]));
    let duration = time[n - 1] + ts;
    let cost = |w: f64, s: f64| swing_linear(record.angle, &time, w, s).map(|(_, rss)| rss);
    let w0 = TAU * guess_hz;
    let (w, s) = grid_search(
        cost,
        (0.9 * w0, 1.1 * w0),
        (-0.5 / duration, 10.0 / duration),
        (21, 21),
        5,
    )
    .ok_or(FitError::Degenerate)?;
    let (theta, rss) = swing_linear(record.angle, &time, w, s).ok_or(FitError::Degenerate)?;
    let residuals = |p: &[f64]| -> Vec<f64> {
        (0..n)
            .map(|j| {
                let t = time[j];
                let e = (-p[1] * t).exp();
                record.angle[j] - (e * (p[2] * (p[0] * t).cos() + p[3] * (p[0] * t).sin()) + p[4])
            })
            .collect()
    };
    let params = [w, s, theta[0], theta[1], theta[2]];
    let steps = [w * 1e-6, 1e-6, 1e-6, 1e-6, 1e-6];
    let sigma = standard_deviations(&residuals, &params, &steps, rss, n)?;
    let amplitude = theta[0].hypot(theta[1]);
    // The mean of the squared amplitude over the record: ∫ A²e^{−2σt} dt / duration.
    let mean_square = if s.abs() * duration > 1e-9 {
        amplitude * amplitude * (1.0 - (-2.0 * s * duration).exp()) / (2.0 * s * duration)
    } else {
        amplitude * amplitude
    };
    let rms_amplitude = mean_square.sqrt();
    // A pendulum of amplitude θ swings slower than a small one by 1/AGM(1, cos(θ/2)).
    let w_small = w * period_ratio(rms_amplitude);
    let natural = (w_small * w_small + s * s).sqrt();
    let natural_sigma = (w_small * w_small * sigma[0] * sigma[0] + s * s * sigma[1] * sigma[1])
        .sqrt()
        / natural.max(f64::MIN_POSITIVE);
    Ok(SwingFit {
        damped_frequency_hz: Estimate {
            value: w / TAU,
            sigma: sigma[0] / TAU,
        },
        decay_per_s: Estimate {
            value: s,
            sigma: sigma[1],
        },
        natural_frequency_hz: Estimate {
            value: natural / TAU,
            sigma: natural_sigma / TAU,
        },
        amplitude_rad: amplitude,
        rms_amplitude_rad: rms_amplitude,
        centre_rad: theta[2],
        residual_rms: (rss / n as f64).sqrt(),
        samples: n,
    })
}

/// The times the angle crosses `mean`, each counted once the angle has gone a fifth of its RMS
/// beyond it (noise near a crossing would count many): the last crossing before that.
fn mean_crossings(angle: &[f64], mean: f64, time: &[f64]) -> Vec<f64> {
    let rms = (angle.iter().map(|a| (a - mean).powi(2)).sum::<f64>() / angle.len() as f64).sqrt();
    let threshold = 0.2 * rms;
    let mut side = 0.0f64;
    let mut last = None;
    let mut crossings = Vec::new();
    for (i, w) in angle.windows(2).enumerate() {
        if (w[0] - mean) * (w[1] - mean) < 0.0 {
            last = Some(time[i] + (mean - w[0]) / (w[1] - w[0]) * (time[i + 1] - time[i]));
        }
        let now = w[1] - mean;
        if now.abs() > threshold && now.signum() != side {
            if side != 0.0 {
                crossings.extend(last);
            }
            side = now.signum();
        }
    }
    crossings
}

/// The period of a pendulum swinging with amplitude `amplitude_rad` over its small-amplitude
/// period: 1/AGM(1, cos(θ/2)) (the complete elliptic integral of the first kind).
pub fn period_ratio(amplitude_rad: f64) -> f64 {
    let (mut a, mut b) = (1.0f64, (amplitude_rad / 2.0).cos().abs());
    for _ in 0..30 {
        if (a - b).abs() < 1e-15 {
            break;
        }
        (a, b) = ((a + b) / 2.0, (a * b).sqrt());
    }
    1.0 / a
}

/// The linear parameters (A, B, c) of a swing at (ω, σ) sampled at `time`, and the residual
/// sum of squares.
fn swing_linear(angle: &[f64], time: &[f64], w: f64, s: f64) -> Option<(Vec<f64>, f64)> {
    let (cos, sin) = time
        .iter()
        .map(|&t| {
            let e = (-s * t).exp();
            let (sin, cos) = (w * t).sin_cos();
            (e * cos, e * sin)
        })
        .unzip();
    least_squares(&[cos, sin, vec![1.0; time.len()]], angle)
}

/// Minimise `cost` over a box by successively finer grids around the best point.
fn grid_search(
    cost: impl Fn(f64, f64) -> Option<f64>,
    a: (f64, f64),
    b: (f64, f64),
    points: (usize, usize),
    rounds: usize,
) -> Option<(f64, f64)> {
    let (mut a_lo, mut a_hi) = a;
    let (mut b_lo, mut b_hi) = b;
    let mut best: Option<(f64, f64, f64)> = None;
    for round in 0..rounds {
        let (na, nb) = if round == 0 { points } else { (11, 11) };
        for i in 0..na {
            let x = a_lo + (a_hi - a_lo) * i as f64 / (na - 1) as f64;
            for j in 0..nb {
                let y = b_lo + (b_hi - b_lo) * j as f64 / (nb - 1) as f64;
                if let Some(c) = cost(x, y).filter(|c| c.is_finite()) {
                    if best.is_none_or(|(_, _, bc)| c < bc) {
                        best = Some((x, y, c));
                    }
                }
            }
        }
        let (x, y, _) = best?;
        let (da, db) = (
            (a_hi - a_lo) / (na - 1) as f64,
            (b_hi - b_lo) / (nb - 1) as f64,
        );
        (a_lo, a_hi) = (x - 2.0 * da, x + 2.0 * da);
        (b_lo, b_hi) = ((y - 2.0 * db).max(b.0), (y + 2.0 * db).min(b.1));
    }
    best.map(|(x, y, _)| (x, y))
}

/// Walk downhill from `start` by compass steps (8 directions), halving the step when none is
/// better, until it is a thousandth of `step`; `b` stays within `b_range`.
fn polish(
    cost: impl Fn(f64, f64) -> Option<f64>,
    start: (f64, f64),
    step: (f64, f64),
    b_range: (f64, f64),
) -> (f64, f64) {
    let finite = |x: f64, y: f64| cost(x, y).filter(|c| c.is_finite());
    let Some(mut best) = finite(start.0, start.1) else {
        return start;
    };
    let (mut x, mut y) = start;
    let (mut dx, mut dy) = step;
    let mut halvings = 0;
    while halvings < 10 {
        let mut moved = false;
        for (i, j) in [
            (1.0, 0.0),
            (-1.0, 0.0),
            (0.0, 1.0),
            (0.0, -1.0),
            (1.0, 1.0),
            (-1.0, -1.0),
            (1.0, -1.0),
            (-1.0, 1.0),
        ] {
            let (cx, cy) = (x + i * dx, (y + j * dy).clamp(b_range.0, b_range.1));
            if let Some(c) = finite(cx, cy).filter(|&c| c < best) {
                (x, y, best) = (cx, cy, c);
                moved = true;
            }
        }
        if !moved {
            dx /= 2.0;
            dy /= 2.0;
            halvings += 1;
        }
    }
    (x, y)
}

/// Least squares of `y` on the columns of `basis`: the coefficients and the residual sum of
/// squares (normal equations on columns scaled to unit norm, solved by Cholesky).
fn least_squares(basis: &[Vec<f64>], y: &[f64]) -> Option<(Vec<f64>, f64)> {
    let p = basis.len();
    let norms: Vec<f64> = basis
        .iter()
        .map(|c| c.iter().map(|v| v * v).sum::<f64>().sqrt())
        .collect();
    if norms.iter().any(|&n| n <= 0.0 || !n.is_finite()) {
        return None;
    }
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    let gram = DMatrix::from_fn(p, p, |i, j| {
        dot(&basis[i], &basis[j]) / (norms[i] * norms[j])
    });
    let rhs = DVector::from_fn(p, |i, _| dot(&basis[i], y) / norms[i]);
    let scaled = gram.cholesky()?.solve(&rhs);
    let theta: Vec<f64> = (0..p).map(|i| scaled[i] / norms[i]).collect();
    let rss = y
        .iter()
        .enumerate()
        .map(|(j, &yj)| {
            let fit: f64 = (0..p).map(|i| theta[i] * basis[i][j]).sum();
            (yj - fit).powi(2)
        })
        .sum();
    Some((theta, rss))
}

/// Standard deviations of all parameters from the residuals' Jacobian at the optimum.
fn standard_deviations(
    residuals: &impl Fn(&[f64]) -> Vec<f64>,
    params: &[f64],
    steps: &[f64],
    rss: f64,
    n: usize,
) -> Result<Vec<f64>, FitError> {
    let p = params.len();
    if n <= p {
        return Err(FitError::TooShort {
            got: n,
            need: p + 1,
        });
    }
    let mut jac = DMatrix::zeros(n, p);
    for k in 0..p {
        let mut plus = params.to_vec();
        let mut minus = params.to_vec();
        plus[k] += steps[k];
        minus[k] -= steps[k];
        let (rp, rm) = (residuals(&plus), residuals(&minus));
        for i in 0..n {
            jac[(i, k)] = (rp[i] - rm[i]) / (2.0 * steps[k]);
        }
    }
    let s2 = rss / (n - p) as f64;
    let info = jac.transpose() * &jac;
    let cov = info.try_inverse().ok_or(FitError::Degenerate)?;
    Ok((0..p).map(|k| (cov[(k, k)].max(0.0) * s2).sqrt()).collect())
}

/// Refuse sampling instants fewer than `n`, not finite, or not increasing.
fn check_times(times: &[f64], n: usize) -> Result<(), FitError> {
    if times.len() < n {
        return Err(FitError::TooShort {
            got: times.len(),
            need: n,
        });
    }
    check_finite(&times[..n])?;
    match (1..n).find(|&j| times[j] <= times[j - 1]) {
        Some(j) => Err(FitError::TimeNotIncreasing {
            sample: j,
            at_s: times[j],
            previous_s: times[j - 1],
        }),
        None => Ok(()),
    }
}

fn check_finite(values: &[f64]) -> Result<(), FitError> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(at) => Err(FitError::NotFinite { at }),
        None => Ok(()),
    }
}

fn min_max(values: &[f64]) -> (f64, f64) {
    values
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        })
}

/// The equivalent length of a simple pendulum of natural frequency `frequency_hz`, in m.
pub fn equivalent_length_m(frequency_hz: Estimate, gravity_m_s2: f64) -> Estimate {
    let w = TAU * frequency_hz.value;
    let value = gravity_m_s2 / (w * w);
    Estimate {
        value,
        sigma: 2.0 * value * frequency_hz.sigma / frequency_hz.value,
    }
}

/// A pendulum's moment of inertia about its pivot from its natural frequency (document 001's
/// method): `J = M·g·l / (4π²f²)`, in kg·m².
pub fn pendulum_inertia_kg_m2(
    frequency_hz: Estimate,
    mass_kg: f64,
    gravity_m_s2: f64,
    com_m: f64,
) -> Estimate {
    let value = mass_kg * gravity_m_s2 * com_m / (4.0 * PI * PI * frequency_hz.value.powi(2));
    Estimate {
        value,
        sigma: 2.0 * value * frequency_hz.sigma / frequency_hz.value,
    }
}

#[cfg(test)]
mod test {
    use super::*;

    /// A deterministic noise source (xorshift), Gaussian by the sum of twelve uniforms.
    struct Noise(u64);

    impl Noise {
        fn gaussian(&mut self) -> f64 {
            let mut sum = 0.0;
            for _ in 0..12 {
                self.0 ^= self.0 << 13;
                self.0 ^= self.0 >> 7;
                self.0 ^= self.0 << 17;
                sum += (self.0 >> 11) as f64 / (1u64 << 53) as f64;
            }
            sum - 6.0
        }
    }

    /// Simulate `T·v̇ + v = K·u(t − d) + b` finely and sample it like an encoder.
    fn servo_record(
        t: f64,
        k: f64,
        b: f64,
        d: f64,
        command: &[f64],
        count_m: f64,
        noise_counts: f64,
    ) -> Vec<f64> {
        let ts = 0.01;
        let fine = 100;
        let h = ts / fine as f64;
        let (mut x, mut v) = (0.0, b);
        let mut noise = Noise(0x9E37_79B9_7F4A_7C15);
        let mut out = Vec::new();
        for j in 0..command.len() {
            let counts = (x / count_m + noise_counts * noise.gaussian()).floor();
            out.push((counts + 0.5) * count_m);
            for i in 0..fine {
                let at = j as f64 * ts + i as f64 * h;
                let k_in = ((at - d) / ts).floor() as isize;
                let u = command[k_in.clamp(0, command.len() as isize - 1) as usize];
                (x, v) = Lag::new(h, t).step(x, v, k * u + b);
            }
        }
        out
    }

    fn pulses(n: usize) -> Vec<f64> {
        (0..n)
            .map(|j| match (j / 30) % 4 {
                0 => 0.0,
                1 => 0.08,
                2 => 0.0,
                _ => -0.08,
            })
            .collect()
    }

    #[test]
    fn a_servo_is_recovered_from_a_quantised_noisy_position() {
        let command = pulses(480);
        let (t, k, b, d) = (0.025, 0.8, 0.02, 0.01);
        let position = servo_record(t, k, b, d, &command, 10e-6, 2.0);
        let record = ServoRecord {
            trusted: None,
            sample_period_s: 0.01,
            times_s: None,
            max_time_constant_s: 2.0,
            command: &command,
            position: &position,
            reaction: None,
        };
        let (fit, _) = fit_servo(&record).unwrap();
        let rel = |e: Estimate, truth: f64| (e.value - truth).abs() / truth;
        assert!(rel(fit.time_constant_s, t) < 0.02, "{fit:?}");
        assert!(rel(fit.gain, k) < 0.01, "{fit:?}");
        assert!((fit.bias.value - b).abs() < 0.001, "{fit:?}");
        assert!((fit.dead_time_s.value - d).abs() < 0.002, "{fit:?}");
        // The stated uncertainty covers the error.
        assert!(!fit.gain.differs_from(k, 4.0), "{fit:?}");
        assert!(!fit.time_constant_s.differs_from(t, 4.0), "{fit:?}");
        assert!(fit.residual_rms < 40e-6, "{fit:?}");
    }

    #[test]
    fn a_reversed_encoder_gives_a_negative_gain() {
        let command = pulses(240);
        let position: Vec<f64> = servo_record(0.01, 1.0, 0.0, 0.004, &command, 10e-6, 0.0)
            .into_iter()
            .map(|x| -x)
            .collect();
        let record = ServoRecord {
            trusted: None,
            sample_period_s: 0.01,
            times_s: None,
            max_time_constant_s: 2.0,
            command: &command,
            position: &position,
            reaction: None,
        };
        let (fit, _) = fit_servo(&record).unwrap();
        assert!((fit.gain.value + 1.0).abs() < 0.01, "{fit:?}");
        assert!((fit.time_constant_s.value - 0.01).abs() < 0.001, "{fit:?}");
        assert!((fit.dead_time_s.value - 0.004).abs() < 0.001, "{fit:?}");
    }

    #[test]
    fn a_servo_that_does_not_move_or_is_not_excited_is_refused() {
        let command = pulses(100);
        let still = vec![0.25; 100];
        let record = ServoRecord {
            trusted: None,
            sample_period_s: 0.01,
            times_s: None,
            max_time_constant_s: 2.0,
            command: &command,
            position: &still,
            reaction: None,
        };
        assert!(matches!(
            fit_servo(&record),
            Err(FitError::NoResponse { .. })
        ));
        let flat = vec![0.1; 100];
        let moving: Vec<f64> = (0..100).map(|j| j as f64 * 1e-3).collect();
        let record = ServoRecord {
            trusted: None,
            sample_period_s: 0.01,
            times_s: None,
            max_time_constant_s: 2.0,
            command: &flat,
            position: &moving,
            reaction: None,
        };
        assert_eq!(fit_servo(&record).unwrap_err(), FitError::NoExcitation);
        let short = ServoRecord {
            trusted: None,
            sample_period_s: 0.01,
            times_s: None,
            max_time_constant_s: 2.0,
            command: &command[..5],
            position: &moving[..5],
            reaction: None,
        };
        assert!(matches!(fit_servo(&short), Err(FitError::TooShort { .. })));
        let mut times: Vec<f64> = (0..100).map(|j| j as f64 * 0.01).collect();
        times[40] = times[39];
        let record = ServoRecord {
            trusted: None,
            times_s: Some(&times),
            command: &command,
            ..short
        };
        assert_eq!(
            fit_servo(&ServoRecord {
                trusted: None,
                position: &moving,
                ..record
            })
            .unwrap_err(),
            FitError::TimeNotIncreasing {
                sample: 40,
                at_s: times[39],
                previous_s: times[39]
            }
        );
        let mut bad = moving.clone();
        bad[7] = f64::NAN;
        let record = ServoRecord {
            trusted: None,
            sample_period_s: 0.01,
            times_s: None,
            max_time_constant_s: 2.0,
            command: &command,
            position: &bad,
            reaction: None,
        };
        assert_eq!(
            fit_servo(&record).unwrap_err(),
            FitError::NotFinite { at: 7 }
        );
    }

    /// A nonlinear pendulum `θ̈ = −(g/l)·sin θ − c·θ̇`, finely integrated, sampled like a
    /// 4096-count encoder with noise.
    fn swing(l: f64, c: f64, amplitude: f64, seconds: f64, noise_counts: f64) -> Vec<f64> {
        let g = 9.81;
        let ts = 0.01;
        let fine = 50;
        let h = ts / fine as f64;
        let (mut th, mut om) = (amplitude, 0.0);
        let count = TAU / 4096.0;
        let mut noise = Noise(12345);
        let f = |th: f64, om: f64| (om, -(g / l) * th.sin() - c * om);
        let mut out = Vec::new();
        for _ in 0..(seconds / ts) as usize {
            let counts = (th / count + noise_counts * noise.gaussian()).floor();
            out.push((counts + 0.5) * count);
            for _ in 0..fine {
                let k1 = f(th, om);
                let k2 = f(th + 0.5 * h * k1.0, om + 0.5 * h * k1.1);
                let k3 = f(th + 0.5 * h * k2.0, om + 0.5 * h * k2.1);
                let k4 = f(th + h * k3.0, om + h * k3.1);
                th += h / 6.0 * (k1.0 + 2.0 * k2.0 + 2.0 * k3.0 + k4.0);
                om += h / 6.0 * (k1.1 + 2.0 * k2.1 + 2.0 * k3.1 + k4.1);
            }
        }
        out
    }

    #[test]
    fn a_swing_gives_the_length_within_a_per_mille_after_the_amplitude_correction() {
        let (l, c) = (0.30, 0.05);
        let angle = swing(l, c, 0.35, 8.0, 2.0);
        let fit = fit_swing(&SwingRecord {
            sample_period_s: 0.01,
            times_s: None,
            angle: &angle,
        })
        .unwrap();
        let length = equivalent_length_m(fit.natural_frequency_hz, 9.81);
        assert!((length.value - l).abs() / l < 0.002, "{length:?} {fit:?}");
        assert!((fit.decay_per_s.value - c / 2.0).abs() < 0.003, "{fit:?}");
        // Without the correction a 20° swing reads the length about 1.5 % long.
        let w = TAU * fit.damped_frequency_hz.value;
        let uncorrected = 9.81 / (w * w + fit.decay_per_s.value.powi(2));
        assert!(uncorrected / l > 1.01, "{uncorrected}");
    }

    #[test]
    fn document_001s_inertia_follows_from_its_swing_frequency() {
        // Three cycles in 1.25 s, M = 0.027 kg, l = 0.153 m, g = 9.8 m/s².
        let j = pendulum_inertia_kg_m2(
            Estimate {
                value: 3.0 / 1.25,
                sigma: 0.0,
            },
            0.027,
            9.8,
            0.153,
        );
        let printed = 0.027 * 9.8 * 0.153 / (4.0 * PI * PI * 2.4 * 2.4);
        assert!((j.value - printed).abs() < 1e-12);
        assert!((j.value - 1.7803e-4).abs() < 0.00005e-4, "{j:?}");
    }

    #[test]
    fn the_period_ratio_matches_the_series() {
        assert!((period_ratio(0.0) - 1.0).abs() < 1e-15);
        let t = 0.2f64;
        let series = 1.0 + t * t / 16.0 + 11.0 * t.powi(4) / 3072.0;
        assert!((period_ratio(t) - series).abs() < 1e-7);
        // 90°: K(sin 45°)·2/π = 1.18034.
        assert!((period_ratio(PI / 2.0) - 1.180_340_599).abs() < 1e-8);
    }

    #[test]
    fn an_angle_that_does_not_swing_is_refused() {
        let still = vec![0.01; 200];
        let result = fit_swing(&SwingRecord {
            sample_period_s: 0.01,
            times_s: None,
            angle: &still,
        });
        assert!(
            matches!(result, Err(FitError::NoResponse { .. })),
            "{result:?}"
        );
    }
}
