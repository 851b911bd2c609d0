//! The identification experiment, cycle by cycle (pure): what to command, and what to keep.
//!
//! The pendulum hangs at rest. The experiment runs in stages, each a fixed time:
//! 1. **settle** — command 0: the drift of a biased servo shows;
//! 2. **probe** — a short open-loop pulse: which way the position sensor counts against the
//!    command (a position loop with the wrong sign would run away), and whether the rig moves
//!    at all;
//! 3. **servo** — pulses in both directions on top of a weak position hold (it keeps a biased
//!    servo, or an arm that coasts for seconds, inside the travel); the record the servo fit
//!    uses;
//! 4. **rest** — the hold alone brings the position back to rest (the rotary arm, which the
//!    last pulse leaves moving; none for the cart, whose servo stops at once);
//! 5. **excite** — the position follows a few periods of a sine at the pendulum's expected
//!    resonance (resonant excitation within the travel), fed forward through the nominal
//!    first-order model;
//! 6. **swing** — the pendulum swings freely, the position held still (the cart) or left
//!    free (the rotary arm: its voltage 0, its motion part of the swing the analysis models);
//!    the record the swing fit uses.
//!
//! The hold is a PD law on the nominal model: `−(h_p·Δx + h_v·Δv)/K` in command units, the
//! velocity by a finite difference over [`VELOCITY_WINDOW`] cycles. Every command stays within
//! the configured limit, and the position within the configured travel of where the
//! experiment started: leaving it is a fault that ends the experiment.

use std::f64::consts::TAU;

/// What the experiment may do and what it expects.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExperimentSpec {
    /// Control period, in s.
    pub sample_period_s: f64,
    /// Largest distance from the start the position may reach (m or rad).
    pub travel: f64,
    /// Largest command (volt-equivalent or V).
    pub command_limit: f64,
    /// Amplitude of the servo pulses (command units).
    pub pulse: f64,
    /// Length of each servo pulse and of each pause between them, in s.
    pub pulse_s: f64,
    /// Amplitude of the open-loop probe pulse (command units).
    pub probe_pulse: f64,
    /// Length of the probe pulse, in s; the probe then rests as long again.
    pub probe_s: f64,
    /// The model's nominal gain (position units per second per command unit), for the
    /// position hold and the excitation before the servo is identified.
    pub nominal_gain: f64,
    /// The model's nominal time constant of the velocity response, in s (the cart's servo
    /// lag, the rotary arm's mechanical time constant).
    pub nominal_time_constant_s: f64,
    /// Position gain of the weak hold, in 1/s.
    pub hold_per_s: f64,
    /// Velocity gain of the weak hold (command per velocity, in units of the nominal gain).
    pub hold_velocity: f64,
    /// The hanging pendulum's resonance as the command drives it, in Hz: the frequency of the
    /// excitation (the cart's simple pendulum; the rotary pendulum swinging with its arm).
    pub expected_swing_hz: f64,
    /// Amplitude of the excitation (m or rad).
    pub excitation: f64,
    /// How many periods the excitation lasts (the rotary arm's ends a quarter period past a
    /// whole one, where the position stands still: its swing leaves the arm unpowered).
    pub excite_periods: f64,
    /// How long the hold alone runs between the servo pulses and the excitation, in s.
    pub rest_s: f64,
    /// Whether the position is held during the free swing (else the command is 0).
    pub hold_during_swing: bool,
    /// How long the free swing is recorded, in s.
    pub swing_s: f64,
}

impl ExperimentSpec {
    /// The experiment for document 000's cart: ±8 cm/s pulses, ±5 cm travel.
    pub fn cart(
        sample_period_s: f64,
        nominal_gain: f64,
        servo_time_constant_s: f64,
        length_m: f64,
        gravity: f64,
    ) -> Self {
        ExperimentSpec {
            sample_period_s,
            travel: 0.05,
            command_limit: 0.5,
            pulse: 0.08,
            pulse_s: 0.3,
            probe_pulse: 0.08,
            probe_s: 0.2,
            nominal_gain,
            nominal_time_constant_s: servo_time_constant_s,
            hold_per_s: 2.0,
            hold_velocity: 0.0,
            expected_swing_hz: (gravity / length_m).sqrt() / TAU,
            excitation: 0.02,
            excite_periods: 1.5,
            rest_s: 0.0,
            hold_during_swing: true,
            swing_s: 8.0,
        }
    }

    /// The experiment for document 001's arm (position = arm angle in rad, command in V):
    /// ±0.05 V pulses of 3 s on a hold of 1.5 rad/s (damping ratio 0.8 on the nominal arm),
    /// ±0.5 rad travel.
    ///
    /// The arm coasts for seconds (its time constant is ~2.9 s), so the pulses are small and
    /// long and the hold has a velocity term: a pulse moves the held arm by about
    /// `pulse·K/hold_per_s` ≈ 0.23 rad.
    pub fn rotary(
        sample_period_s: f64,
        nominal_gain_rad_s_v: f64,
        time_constant_s: f64,
        swing_hz: f64,
    ) -> Self {
        let (w, zeta) = (1.5, 0.8);
        ExperimentSpec {
            sample_period_s,
            travel: 0.5,
            command_limit: 3.0,
            pulse: 0.05,
            pulse_s: 3.0,
            probe_pulse: 0.2,
            probe_s: 0.1,
            nominal_gain: nominal_gain_rad_s_v,
            nominal_time_constant_s: time_constant_s,
            // The nominal arm θ̈ = (K·u − θ̇)/τ under the hold closes to ω², 2ζω.
            hold_per_s: time_constant_s * w * w,
            hold_velocity: (2.0 * zeta * w * time_constant_s - 1.0).max(0.0),
            expected_swing_hz: swing_hz,
            excitation: 0.05,
            excite_periods: 2.25,
            rest_s: 3.0,
            hold_during_swing: false,
            swing_s: 8.0,
        }
    }

    /// The largest servo time constant the fit searches, in s: five times the nominal, at
    /// least 2 s.
    pub fn max_time_constant_s(&self) -> f64 {
        (5.0 * self.nominal_time_constant_s).max(2.0)
    }

    fn cycles(&self, seconds: f64) -> usize {
        (seconds / self.sample_period_s).round() as usize
    }
}

/// The stage of the experiment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Stage {
    Settle,
    Probe,
    Servo,
    Rest,
    Excite,
    Swing,
}

const SETTLE_CYCLES: usize = 50;
/// Pulses of the servo stage, in the pattern 0, +, 0, −.
const SERVO_PATTERNS: usize = 4;
/// Cycles the hold's velocity is differenced over.
pub const VELOCITY_WINDOW: usize = 5;

/// What a cycle measured, in SI units and as the sensors count (signs unknown).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// When the sensors sampled: the cycle's SYNC, in s (any origin).
    pub time_s: f64,
    pub position: f64,
    pub angle: f64,
    /// Both sensors answered in this cycle; false: a value is held from an earlier one.
    pub fresh: bool,
}

/// What the experiment asks for this cycle.
#[derive(Debug, Clone, PartialEq)]
pub enum Step {
    /// Command this, in command units.
    Command(f64),
    /// The experiment is over: command 0 and stop.
    Done,
    /// The experiment cannot go on: safe stop.
    Fault(ExperimentFault),
}

/// Why the experiment stopped early.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ExperimentFault {
    #[error(
        "the rig does not move: a {pulse} pulse for {seconds:.2} s moved the position by {moved:.2e} \
         (the drive is disabled, a cable is off, or the position sensor reads something else)"
    )]
    NoMotion {
        pulse: f64,
        seconds: f64,
        moved: f64,
    },
    #[error(
        "the position left the travel: {offset:+.4} from the start, limit ±{travel} (stage {stage:?})"
    )]
    Travel {
        offset: f64,
        travel: f64,
        stage: Stage,
    },
    #[error("a sample is not finite in stage {stage:?}")]
    NotFinite { stage: Stage },
}

/// One cycle of the record: what was measured and what was commanded after it.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Row {
    pub stage: Stage,
    /// The cycle's SYNC, in s (any origin).
    pub time_s: f64,
    /// Both sensors answered in this cycle ([`Sample::fresh`]).
    pub fresh: bool,
    pub position: f64,
    pub angle: f64,
    pub command: f64,
}

/// The experiment in progress.
#[derive(Debug, Clone)]
pub struct Experiment {
    spec: ExperimentSpec,
    cycle: usize,
    start: Option<f64>,
    /// +1 if the position counts the way the command moves it, −1 if the other way.
    direction: Option<f64>,
    rows: Vec<Row>,
}

impl Experiment {
    /// An experiment about to start.
    pub fn new(spec: ExperimentSpec) -> Experiment {
        Experiment {
            spec,
            cycle: 0,
            start: None,
            direction: None,
            rows: Vec::new(),
        }
    }

    /// Everything recorded so far.
    pub fn rows(&self) -> &[Row] {
        &self.rows
    }

    /// How the position counts against the command, once the probe has told (+1 or −1).
    pub fn direction(&self) -> Option<f64> {
        self.direction
    }

    /// The first cycle of each stage after settling: probe, servo, rest, excite, swing, and
    /// the end.
    fn bounds(&self) -> [usize; 6] {
        let spec = &self.spec;
        let probe = SETTLE_CYCLES;
        let servo = probe + 2 * spec.cycles(spec.probe_s);
        let rest = servo + SERVO_PATTERNS * 4 * spec.cycles(spec.pulse_s);
        let excite = rest + spec.cycles(spec.rest_s);
        let swing = excite + spec.cycles(spec.excite_periods / spec.expected_swing_hz);
        [
            probe,
            servo,
            rest,
            excite,
            swing,
            swing + spec.cycles(spec.swing_s),
        ]
    }

    /// The stage of cycle `k`, or `None` past the end.
    fn stage_at(&self, k: usize) -> Option<Stage> {
        let [probe, servo, rest, excite, swing, end] = self.bounds();
        Some(match k {
            _ if k < probe => Stage::Settle,
            _ if k < servo => Stage::Probe,
            _ if k < rest => Stage::Servo,
            _ if k < excite => Stage::Rest,
            _ if k < swing => Stage::Excite,
            _ if k < end => Stage::Swing,
            _ => return None,
        })
    }

    /// Where the nominal first-order model (gain K, time constant τ) is after the probe: a
    /// pulse of `probe_s`, then as long at rest.
    fn expected_probe_motion(&self) -> f64 {
        let spec = &self.spec;
        let (k, tau) = (spec.nominal_gain, spec.nominal_time_constant_s.max(0.0));
        let h = spec.cycles(spec.probe_s) as f64 * spec.sample_period_s;
        let decay = if tau > 0.0 { (-h / tau).exp() } else { 0.0 };
        let velocity = k * spec.probe_pulse * (1.0 - decay);
        let during = k * spec.probe_pulse * h - velocity * tau;
        during + velocity * tau * (1.0 - decay)
    }

    /// Take this cycle's sample and decide its command.
    pub fn step(&mut self, sample: Sample) -> Step {
        let k = self.cycle;
        let Some(stage) = self.stage_at(k) else {
            return Step::Done;
        };
        if !(sample.position.is_finite() && sample.angle.is_finite()) {
            return Step::Fault(ExperimentFault::NotFinite { stage });
        }
        let start = *self.start.get_or_insert(sample.position);
        let offset = sample.position - start;
        if offset.abs() > self.spec.travel {
            return Step::Fault(ExperimentFault::Travel {
                offset,
                travel: self.spec.travel,
                stage,
            });
        }
        let [probe_start, probe_end, _, excite_start, _, _] = self.bounds();
        let probe_cycles = self.spec.cycles(self.spec.probe_s);
        if k == probe_end {
            // The displacement over the pulse and its rest, less the drift seen while settling.
            let at = |i: usize| self.rows[i].position;
            let drift_per_cycle = (at(probe_start - 1) - at(0)) / (probe_start - 1) as f64;
            let moved = at(probe_end - 1)
                - at(probe_start)
                - drift_per_cycle * (probe_end - 1 - probe_start) as f64;
            let expected = self.expected_probe_motion();
            if moved.abs() < 0.2 * expected.abs() {
                return Step::Fault(ExperimentFault::NoMotion {
                    pulse: self.spec.probe_pulse,
                    seconds: probe_cycles as f64 * self.spec.sample_period_s,
                    moved,
                });
            }
            self.direction = Some(moved.signum());
        }
        let direction = self.direction.unwrap_or(1.0);
        let spec = &self.spec;
        let gain = spec.nominal_gain.abs().max(f64::MIN_POSITIVE);
        let velocity = if k >= VELOCITY_WINDOW {
            (sample.position - self.rows[k - VELOCITY_WINDOW].position)
                / (VELOCITY_WINDOW as f64 * spec.sample_period_s)
        } else {
            0.0
        };
        // The weak hold around `target` moving at `target_velocity`, in command units.
        let hold = |target: f64, target_velocity: f64| {
            -direction
                * (spec.hold_per_s * (offset - target)
                    + spec.hold_velocity * (velocity - target_velocity))
                / gain
        };
        let command = match stage {
            Stage::Settle => 0.0,
            Stage::Probe => {
                if k < probe_start + probe_cycles {
                    spec.probe_pulse
                } else {
                    0.0
                }
            }
            Stage::Servo => {
                let pattern = (k - probe_end) / spec.cycles(spec.pulse_s) % 4;
                let pulse = match pattern {
                    1 => spec.pulse,
                    3 => -spec.pulse,
                    _ => 0.0,
                };
                pulse + hold(0.0, 0.0)
            }
            Stage::Excite => {
                let t = (k - excite_start) as f64 * spec.sample_period_s;
                let w = TAU * spec.expected_swing_hz;
                let (sin, cos) = (w * t).sin_cos();
                let (target, target_velocity) = (spec.excitation * sin, spec.excitation * w * cos);
                // The nominal model's command for this motion: (τ·a + v)/K.
                let acceleration = -spec.excitation * w * w * sin;
                let feedforward = direction
                    * (spec.nominal_time_constant_s * acceleration + target_velocity)
                    / gain;
                feedforward + hold(target, target_velocity)
            }
            Stage::Rest => hold(0.0, 0.0),
            Stage::Swing if spec.hold_during_swing => hold(0.0, 0.0),
            Stage::Swing => 0.0,
        };
        let command = command.clamp(-spec.command_limit, spec.command_limit);
        self.rows.push(Row {
            stage,
            time_s: sample.time_s,
            fresh: sample.fresh,
            position: sample.position,
            angle: sample.angle,
            command,
        });
        self.cycle += 1;
        Step::Command(command)
    }
}
