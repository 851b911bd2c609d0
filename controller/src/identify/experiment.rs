//! The identification experiment, cycle by cycle (pure): what to command, and what to keep.
//!
//! The pendulum hangs at rest. The experiment runs in stages, each a fixed number of control
//! cycles:
//! 1. **settle** — command 0: the drift of a biased servo shows;
//! 2. **probe** — a short open-loop pulse: which way the position sensor counts against the
//!    command (a position loop with the wrong sign would run away), and whether the rig moves
//!    at all;
//! 3. **servo** — pulses in both directions on top of a weak position hold (it keeps a biased
//!    servo inside the travel); the record the servo fit uses;
//! 4. **excite** — the position follows one and a half periods of a sine at the pendulum's
//!    expected frequency (resonant excitation within the travel);
//! 5. **swing** — the position held still while the pendulum swings freely; the record the
//!    swing fit uses.
//!
//! Every command stays within the configured limit, and the position within the configured
//! travel of where the experiment started: leaving it is a fault that ends the experiment.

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
    /// Amplitude of the probe and servo pulses (command units).
    pub pulse: f64,
    /// The model's nominal gain (position units per second per command unit), for the
    /// position hold and the excitation before the servo is identified.
    pub nominal_gain: f64,
    /// Gain of the weak position hold, in 1/s.
    pub hold_per_s: f64,
    /// The pendulum's expected natural frequency (hanging), in Hz.
    pub expected_swing_hz: f64,
    /// Amplitude of the excitation (m or rad).
    pub excitation: f64,
    /// How long the free swing is recorded, in s.
    pub swing_s: f64,
}

impl ExperimentSpec {
    /// The experiment for document 000's cart: ±8 cm/s pulses, ±5 cm travel.
    pub fn cart(sample_period_s: f64, nominal_gain: f64, length_m: f64, gravity: f64) -> Self {
        ExperimentSpec {
            sample_period_s,
            travel: 0.05,
            command_limit: 0.5,
            pulse: 0.08,
            nominal_gain,
            hold_per_s: 2.0,
            expected_swing_hz: (gravity / length_m).sqrt() / TAU,
            excitation: 0.02,
            swing_s: 8.0,
        }
    }
}

impl ExperimentSpec {
    /// The experiment for document 001's arm (position = arm angle in rad, command in V):
    /// ±1.5 V pulses, ±0.5 rad travel.
    pub fn rotary(sample_period_s: f64, nominal_gain_rad_s_v: f64, swing_hz: f64) -> Self {
        ExperimentSpec {
            sample_period_s,
            travel: 0.5,
            command_limit: 3.0,
            pulse: 1.5,
            nominal_gain: nominal_gain_rad_s_v,
            hold_per_s: 2.0,
            expected_swing_hz: swing_hz,
            excitation: 0.1,
            swing_s: 8.0,
        }
    }
}

/// The stage of the experiment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Stage {
    Settle,
    Probe,
    Servo,
    Excite,
    Swing,
}

const SETTLE_CYCLES: usize = 50;
const PROBE_CYCLES: usize = 20;
const PROBE_REST_CYCLES: usize = 20;
/// Pulses of the servo stage: 0.3 s each at Ts = 10 ms, in the pattern 0, +, 0, −.
const PULSE_CYCLES: usize = 30;
const SERVO_PATTERNS: usize = 4;

/// What a cycle measured, in SI units and as the sensors count (signs unknown).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    pub position: f64,
    pub angle: f64,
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

    fn swing_start(&self) -> usize {
        SETTLE_CYCLES
            + PROBE_CYCLES
            + PROBE_REST_CYCLES
            + SERVO_PATTERNS * 4 * PULSE_CYCLES
            + self.excite_cycles()
    }

    fn excite_cycles(&self) -> usize {
        (1.5 / self.spec.expected_swing_hz / self.spec.sample_period_s).round() as usize
    }

    /// The stage of cycle `k`, or `None` past the end.
    fn stage_at(&self, k: usize) -> Option<Stage> {
        let probe = SETTLE_CYCLES;
        let servo = probe + PROBE_CYCLES + PROBE_REST_CYCLES;
        let excite = servo + SERVO_PATTERNS * 4 * PULSE_CYCLES;
        let swing = self.swing_start();
        let end = swing + (self.spec.swing_s / self.spec.sample_period_s).round() as usize;
        Some(match k {
            _ if k < probe => Stage::Settle,
            _ if k < servo => Stage::Probe,
            _ if k < excite => Stage::Servo,
            _ if k < swing => Stage::Excite,
            _ if k < end => Stage::Swing,
            _ => return None,
        })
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
        let probe_start = SETTLE_CYCLES;
        let probe_end = probe_start + PROBE_CYCLES + PROBE_REST_CYCLES;
        if k == probe_end {
            // The displacement over the pulse and its rest, less the drift seen while settling.
            let at = |i: usize| self.rows[i].position;
            let drift_per_cycle = (at(probe_start - 1) - at(0)) / (probe_start - 1) as f64;
            let moved = at(probe_end - 1)
                - at(probe_start)
                - drift_per_cycle * (probe_end - 1 - probe_start) as f64;
            let expected = self.spec.pulse
                * self.spec.nominal_gain
                * PROBE_CYCLES as f64
                * self.spec.sample_period_s;
            if moved.abs() < 0.2 * expected.abs() {
                return Step::Fault(ExperimentFault::NoMotion {
                    pulse: self.spec.pulse,
                    seconds: PROBE_CYCLES as f64 * self.spec.sample_period_s,
                    moved,
                });
            }
            self.direction = Some(moved.signum());
        }
        let direction = self.direction.unwrap_or(1.0);
        let gain = self.spec.nominal_gain.abs().max(f64::MIN_POSITIVE);
        // The weak hold around `target`, in command units.
        let hold = |target: f64| -self.spec.hold_per_s * direction * (offset - target) / gain;
        let command = match stage {
            Stage::Settle => 0.0,
            Stage::Probe => {
                if k < probe_start + PROBE_CYCLES {
                    self.spec.pulse
                } else {
                    0.0
                }
            }
            Stage::Servo => {
                let pattern = (k - probe_end) / PULSE_CYCLES % 4;
                let pulse = match pattern {
                    1 => self.spec.pulse,
                    3 => -self.spec.pulse,
                    _ => 0.0,
                };
                pulse + hold(0.0)
            }
            Stage::Excite => {
                let t = (k - (self.swing_start() - self.excite_cycles())) as f64
                    * self.spec.sample_period_s;
                let w = TAU * self.spec.expected_swing_hz;
                let target = self.spec.excitation * (w * t).sin();
                let feedforward = direction * self.spec.excitation * w * (w * t).cos() / gain;
                feedforward + hold(target)
            }
            Stage::Swing => hold(0.0),
        };
        let command = command.clamp(-self.spec.command_limit, self.spec.command_limit);
        self.rows.push(Row {
            stage,
            position: sample.position,
            angle: sample.angle,
            command,
        });
        self.cycle += 1;
        Step::Command(command)
    }
}
