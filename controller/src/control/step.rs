//! One control cycle, pure: measurements in; estimate, supervision, law; command and telemetry
//! row out.
//!
//! [`ControlStep`] owns what the loop decides with from cycle to cycle: the [`Phase`], the
//! estimator, the law, the swing-up controller and the CiA 402 enable sequence. It is told the
//! measurements of a cycle ([`ControlStep::measure`]), the SYNC ([`ControlStep::on_sync`]) and
//! when to compute ([`ControlStep::compute`]). It never sees a frame, a clock or a bus: the
//! master converts frames to measurements and passes the times in.
//!
//! With an identification [`Experiment`] the loop runs it instead of balancing: once the drive
//! is enabled and both sensors have reported, each cycle's command is the experiment's, from
//! the raw measurements (no configured sign applied: identification must not trust them); the
//! supervisor keeps watching the sensors and the soft limit, not the angle (the pendulum
//! hangs), and the experiment's end or fault stops the loop.

use std::time::Duration;

use nalgebra::DVector;
use protocol::cia402::{Controlword, State, Statusword};

use crate::control::enable::{self, EnableSequence};
use crate::control::estimator::{Estimator, FiniteDifference};
use crate::control::law::{Law, MpcMark};
use crate::control::reference::Reference;
use crate::control::supervisor::{self, Limits, Observation, StopCause};
use crate::control::swing_up::{Mode, SwingUp};
use crate::identify::experiment::{self, Experiment, ExperimentSpec, Sample};
use crate::plan::Plan;
use crate::telemetry::Row;

/// What the loop is doing in a cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// Bringing the drive to operation enabled (command 0).
    Enabling,
    /// Swinging the pendulum up.
    SwingUp,
    /// Balancing.
    Balancing,
    /// Running the identification experiment.
    Identifying,
    /// Safe-stopped (command 0, drive quick-stopped or disabled).
    Stopped,
}

impl Phase {
    /// The name used in the CSV.
    pub fn name(self) -> &'static str {
        match self {
            Phase::Enabling => "enabling",
            Phase::SwingUp => "swing-up",
            Phase::Balancing => "balancing",
            Phase::Identifying => "identifying",
            Phase::Stopped => "stopped",
        }
    }
}

/// One measurement of a cycle, in SI units (and the raw counts telemetry shows).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Measurement {
    /// The cart (or arm) position: from its encoder, or the drive's position actual.
    Position { counts: i64, si: f64 },
    /// The pendulum angle from its encoder, in rad (any multiple of 2π).
    Angle { counts: i64, si: f64 },
    /// The drive's statusword and its actual velocity.
    Drive {
        statusword: Statusword,
        velocity_si: f64,
    },
}

/// The command of one cycle: controlword and target in SI units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    /// The controlword.
    pub controlword: Controlword,
    /// Target velocity in m/s or voltage in V.
    pub target_si: f64,
}

/// What one computed cycle produced.
#[derive(Debug, Clone, PartialEq)]
pub struct Computed {
    /// The command to send.
    pub command: Command,
    /// The telemetry row of the cycle.
    pub row: Row,
    /// The supervisor's cause, when this cycle stops the loop.
    pub cause: Option<StopCause>,
    /// The phase the swing-up controller switched to in this cycle, if it switched.
    pub switched: Option<Phase>,
}

/// The state of the control loop between cycles.
#[derive(Debug, Clone)]
pub struct ControlStep {
    plan: Plan,
    reference: Reference,
    limits: Limits,
    phase: Phase,
    estimator: Estimator,
    law: Law,
    /// Latest positions in SI units and raw counts, and when each was last fresh.
    measured: [f64; 2],
    counts: [i64; 2],
    fresh: [bool; 2],
    age: [u32; 2],
    seen: [bool; 2],
    drive_state: Option<State>,
    drive_velocity: f64,
    enable: EnableSequence,
    /// When balancing (or swing-up) first started: loop time 0.
    balancing_since: Option<Duration>,
    sync_at: Duration,
    /// The last two commands computed, newest first.
    commands: [f64; 2],
    /// Workspace of `compute`: this cycle's state estimate and reference state.
    x: DVector<f64>,
    reference_state: DVector<f64>,
    /// Node IDs of the position and angle sources (for stale-encoder causes).
    sources: [u8; 2],
    /// Finite differences, run alongside: the estimate while swinging up.
    fallback: FiniteDifference,
    /// The swing-up controller, when the run starts hanging down.
    swing: Option<SwingUp>,
    /// Never enable the drive.
    dry_run: bool,
    /// The identification experiment, when the loop runs one instead of balancing.
    experiment: Option<Experiment>,
}

impl ControlStep {
    /// A loop about to enable the drive; `sources` are the node IDs of the position and angle
    /// measurements, `swing` the swing-up controller when the plan swings up.
    pub fn new(
        plan: Plan,
        reference: Reference,
        limits: Limits,
        sources: [u8; 2],
        swing: Option<SwingUp>,
        dry_run: bool,
    ) -> Self {
        let n = plan.state_names.len();
        ControlStep {
            estimator: plan.estimator.clone(),
            law: plan.law(),
            fallback: FiniteDifference::new(plan.layout, n, plan.sample_period_s),
            plan,
            reference,
            limits,
            phase: Phase::Enabling,
            measured: [0.0; 2],
            counts: [0; 2],
            fresh: [false; 2],
            age: [0; 2],
            seen: [false; 2],
            drive_state: None,
            drive_velocity: 0.0,
            enable: EnableSequence::new(),
            balancing_since: None,
            sync_at: Duration::ZERO,
            commands: [0.0; 2],
            x: DVector::zeros(n),
            reference_state: DVector::zeros(n),
            sources,
            swing,
            dry_run,
            experiment: None,
        }
    }

    /// The same loop running the identification experiment of `spec` instead of balancing.
    pub fn with_experiment(mut self, spec: ExperimentSpec) -> Self {
        self.experiment = Some(Experiment::new(spec));
        self
    }

    /// Return what the identification experiment recorded (empty without one).
    pub fn experiment_rows(&self) -> &[experiment::Row] {
        self.experiment.as_ref().map_or(&[], |e| e.rows())
    }

    /// Return the node of a sensor that has not reported once since the start.
    pub fn unseen_source(&self) -> Option<u8> {
        (0..2).find(|&i| !self.seen[i]).map(|i| self.sources[i])
    }

    /// Return the plan the loop runs.
    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    /// Return the phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// Return the drive's last reported state.
    pub fn drive_state(&self) -> Option<State> {
        self.drive_state
    }

    /// Return when balancing (or swing-up) first started.
    pub fn balancing_since(&self) -> Option<Duration> {
        self.balancing_since
    }

    /// Whether both measurements of this cycle are in.
    pub fn both_fresh(&self) -> bool {
        self.fresh == [true; 2]
    }

    /// Whether the drive is at rest (see [`enable::at_rest`]).
    pub fn drive_at_rest(&self) -> bool {
        enable::at_rest(self.drive_state, self.drive_velocity)
    }

    /// Enable the drive again from scratch, with the estimator and the law as at the start
    /// (the plant moved while the drive was away); loop time keeps running.
    pub fn restart_enabling(&mut self) {
        let plan = &self.plan;
        self.phase = Phase::Enabling;
        self.estimator = plan.estimator.clone();
        self.law = plan.law();
        self.drive_state = None;
        self.drive_velocity = 0.0;
        self.enable = EnableSequence::new();
        self.commands = [0.0; 2];
        self.fallback =
            FiniteDifference::new(plan.layout, plan.state_names.len(), plan.sample_period_s);
    }

    /// Fold in one measurement; a drive fault outside enabling is returned as the cause.
    pub fn measure(&mut self, m: Measurement) -> Option<StopCause> {
        match m {
            Measurement::Position { counts, si } => self.fresh_value(0, counts, si),
            Measurement::Angle { counts, si } => {
                // Kept continuous (no jump at ±π while swinging); wrapped where it is used.
                let angle = if self.seen[1] {
                    self.measured[1] + wrap_angle(si - self.measured[1])
                } else {
                    si
                };
                self.fresh_value(1, counts, angle);
            }
            Measurement::Drive {
                statusword,
                velocity_si,
            } => {
                let state = statusword.state();
                self.drive_state = state;
                self.drive_velocity = velocity_si;
                if state == Some(State::Fault) && self.phase != Phase::Enabling {
                    return Some(StopCause::DriveFault {
                        statusword: statusword.0,
                    });
                }
            }
        }
        None
    }

    fn fresh_value(&mut self, i: usize, counts: i64, si: f64) {
        self.counts[i] = counts;
        self.measured[i] = si;
        self.fresh[i] = true;
        self.seen[i] = true;
        self.age[i] = 0;
    }

    /// A SYNC went out at `t`: a new cycle. Returns true when the loop starts balancing (or
    /// swinging up) with it: the drive is ready and both measurements have been seen.
    pub fn on_sync(&mut self, t: Duration) -> bool {
        self.sync_at = t;
        self.fresh = [false; 2];
        // Balancing needs both positions: an encoder that missed its NMT start (a lost frame)
        // sends none until it is started again, and the loop must not balance blind meanwhile.
        if self.phase == Phase::Enabling
            && self.drive_state == Some(enable::ready_state(self.dry_run))
            && self.seen == [true; 2]
        {
            self.phase = if self.experiment.is_some() {
                Phase::Identifying
            } else if self.plan.swing_up {
                Phase::SwingUp
            } else {
                Phase::Balancing
            };
            // After a re-enable the reference and the telemetry keep their time.
            self.balancing_since.get_or_insert(t);
            return true;
        }
        false
    }

    /// Estimate, supervise, run the law: the cycle's command, row and stop cause. `stopping`
    /// says the loop is already stopping (command zero, quick stop); `latency` is the time
    /// from the SYNC to now, `sync_counter` the SYNC's counter (both for the row).
    pub fn compute(&mut self, stopping: bool, latency: Duration, sync_counter: u8) -> Computed {
        let plan = &self.plan;
        for i in 0..2 {
            if !self.fresh[i] && self.seen[i] {
                self.age[i] += 1;
            }
        }
        let swinging = self.phase == Phase::SwingUp;
        let continuous = [
            plan.position_sign * self.measured[0],
            plan.angle_sign * self.measured[1],
        ];
        let y = if swinging {
            continuous
        } else {
            [continuous[0], wrap_angle(continuous[1])]
        };
        // The command that acted on the plant during the period that just ended: the previous
        // one, or the one before it when commands act one sample late (cyclic synchronous).
        let acting = if plan.delay_steps > 0 {
            self.commands[1]
        } else {
            self.commands[0]
        };
        // Far from upright the linear model means nothing: swing-up runs on finite differences,
        // and the Kalman filter takes over from their estimate when balancing starts.
        let fd = self.fallback.update(&continuous);
        if swinging || self.phase == Phase::Identifying {
            self.x.copy_from(fd);
        } else {
            self.x.copy_from(self.estimator.update(&y, acting));
        }
        let t = self
            .balancing_since
            .map_or(0.0, |t0| self.sync_at.saturating_sub(t0).as_secs_f64());
        let r = if matches!(self.phase, Phase::Enabling | Phase::Identifying) {
            0.0
        } else {
            self.reference.at(t)
        };
        self.reference_state.fill(0.0);
        self.reference_state[plan.position_index] = r;

        let mut cause = None;
        if !stopping
            && matches!(
                self.phase,
                Phase::Balancing | Phase::SwingUp | Phase::Identifying
            )
        {
            let obs = Observation {
                encoder_age: [
                    (self.sources[0], self.age[0]),
                    (self.sources[1], self.age[1]),
                ],
                angle_rad: y[1],
                position: y[0],
                balancing: self.phase == Phase::Balancing,
            };
            cause = supervisor::check(&self.limits, &obs);
        }
        // The experiment sees the sensors as they count, before any configured sign.
        let fresh = self.both_fresh();
        let identify = match (self.phase, self.experiment.as_mut()) {
            (Phase::Identifying, Some(e)) if !stopping && cause.is_none() => {
                match e.step(Sample {
                    time_s: self.sync_at.as_secs_f64(),
                    position: self.measured[0],
                    angle: self.measured[1],
                    fresh,
                }) {
                    experiment::Step::Command(u) => Some(u),
                    experiment::Step::Done => {
                        cause = Some(StopCause::ExperimentDone);
                        None
                    }
                    experiment::Step::Fault(f) => {
                        cause = Some(StopCause::Experiment {
                            reason: f.to_string(),
                        });
                        None
                    }
                }
            }
            _ => None,
        };
        let stopping = stopping || cause.is_some();

        let mut switched = None;
        // A predictive law marks every row; the state feedback marks none.
        let mut mpc = self.law.is_predictive().then_some(MpcMark::Idle);
        let (u, saturated, controlword) = match self.phase {
            Phase::Enabling if !stopping => {
                let cw = self.enable.command(self.drive_state);
                self.law.reset();
                (0.0, false, cw)
            }
            Phase::Balancing | Phase::SwingUp if !stopping => {
                let (u, saturated, mark) = self.law_or_swing(&mut switched);
                if let Some(mark) = mark {
                    mpc = Some(mark);
                }
                (u, saturated, Controlword::enable_operation())
            }
            Phase::Identifying if !stopping => (
                identify.unwrap_or(0.0),
                false,
                Controlword::enable_operation(),
            ),
            _ => {
                // Safe stop: command zero and quick-stop the drive.
                self.phase = Phase::Stopped;
                (0.0, false, Controlword::quick_stop())
            }
        };
        self.commands = [u, self.commands[0]];
        self.enable.sent(controlword);
        let plan = &self.plan;
        // The model's command acts on the plant; the drive's known demand offset is cancelled
        // on top (the estimator is told the model's command, above).
        let u = if matches!(self.phase, Phase::Balancing | Phase::SwingUp) {
            u + plan.command_offset_u
        } else {
            u
        };
        Computed {
            command: Command {
                controlword,
                target_si: plan.command_sign * u * plan.command_per_u,
            },
            row: Row {
                time_s: t,
                sync_counter,
                counts: self.counts,
                estimate: self.x.iter().copied().collect(),
                reference: r,
                u,
                saturated,
                mpc,
                latency_us: latency.as_micros().min(u128::from(u32::MAX)) as u32,
                phase: self.phase,
            },
            cause,
            switched,
        }
    }

    /// The balancing law, or the swing-up controller with its switching: command, whether it
    /// saturated, and how a predictive law came to it.
    fn law_or_swing(&mut self, switched: &mut Option<Phase>) -> (f64, bool, Option<MpcMark>) {
        let plan = &self.plan;
        let x = &self.x;
        let Some(swing) = self.swing.as_mut() else {
            let out = self.law.compute(x, &self.reference_state);
            return (out.u, out.saturated, out.mpc);
        };
        match (self.phase, swing.update(x.as_slice())) {
            (Phase::SwingUp, Mode::Balance) => {
                self.phase = Phase::Balancing;
                *switched = Some(Phase::Balancing);
                self.law.reset();
                if let Estimator::Kalman(k) = &mut self.estimator {
                    let mut fd = self.fallback.estimate().clone();
                    fd[plan.angle_index] = wrap_angle(fd[plan.angle_index]);
                    k.set_estimate(&fd);
                }
            }
            (Phase::Balancing, Mode::SwingUp) => {
                self.phase = Phase::SwingUp;
                *switched = Some(Phase::SwingUp);
            }
            _ => {}
        }
        if self.phase == Phase::Balancing {
            let mut upright = x.clone();
            upright[plan.angle_index] = wrap_angle(upright[plan.angle_index]);
            let out = self.law.compute(&upright, &self.reference_state);
            (out.u, out.saturated, out.mpc)
        } else {
            let u = swing.command(x.as_slice());
            (u, u.abs() >= plan.u_max, None)
        }
    }
}

/// An angle in (−π, π]: the swing-up's definition, so both phases wrap alike.
pub use crate::control::swing_up::wrap_angle;
