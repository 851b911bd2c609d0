//! The control law: state feedback with optional integral action and saturation (pure).
//!
//! `u = −k_x·(x̂ − x_ref) − k_d·u_prev − k_i·z`, where `u_prev` is the command still in flight
//! (present when the design accounts for one sample of actuation delay) and `z` the integral of
//! the position error (LQI). The integral is frozen while the command saturates (anti-windup by
//! conditional integration), and the command is clamped to ±U_max before it leaves.
//!
//! With a [`Predictive`] part the command is instead the first input of the constrained
//! program of `design::Mpc` over the same state `[x̂ − x_ref; u_prev; z]`, solved every cycle;
//! when it fails or reaches its iteration cap, the state feedback above gives the command of
//! that cycle, and the cycle's [`MpcMark`] says which.

use design::{Mpc, Solve, StageModel};
use nalgebra::{DMatrix, DVector};

use super::estimator::NonlinearPrediction;

/// Gains of the law, as designed.
#[derive(Debug, Clone, PartialEq)]
pub struct Gains {
    /// Feedback on the plant state (length n).
    pub state: DVector<f64>,
    /// Feedback on the command in flight (one-sample delay design), if any.
    pub delayed_input: Option<f64>,
    /// Feedback on the integral of the position error (LQI), if any.
    pub integral: Option<f64>,
}

/// How the command of a cycle came about when the law is predictive.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MpcMark {
    /// The law did not run this cycle (enabling, swinging up, stopped).
    Idle,
    /// The program was solved; its first input is the command.
    Solved { iterations: u32 },
    /// The solver reached its iteration cap: the LQR command.
    Capped { iterations: u32 },
    /// The solver failed (or a failure was injected): the LQR command.
    Failed { iterations: u32 },
}

impl MpcMark {
    /// The name in the telemetry's `mpc` column.
    pub fn name(self) -> &'static str {
        match self {
            MpcMark::Idle => "-",
            MpcMark::Solved { .. } => "solved",
            MpcMark::Capped { .. } => "capped",
            MpcMark::Failed { .. } => "failed",
        }
    }

    /// Solver iterations spent this cycle.
    pub fn iterations(self) -> u32 {
        match self {
            MpcMark::Idle => 0,
            MpcMark::Solved { iterations }
            | MpcMark::Capped { iterations }
            | MpcMark::Failed { iterations } => iterations,
        }
    }
}

/// The predictive part of a law: the programs, and which of the law's states they predict.
#[derive(Debug, Clone)]
pub struct Predictive {
    /// The programs by the pendulum angle (rad, ≥ 0) of their linearisation; the one nearest
    /// the estimate's |angle| runs.
    programs: Vec<(f64, Mpc)>,
    /// Index of the pendulum angle in the plant state.
    angle_index: usize,
    /// The program's state holds the command in flight after the plant state.
    in_flight: bool,
    /// The program's state ends with the integral of the position error.
    integral: bool,
    /// Treat every k-th solve as failed (0: never): the fallback's test hook.
    fail_every: u32,
    solves: u64,
    /// Workspace: the program's state.
    xi: DVector<f64>,
    /// The plant's nonlinear model, linearised along the predicted trajectory every cycle
    /// (None: the programs' own models).
    relinearisation: Option<Relinearisation>,
}

/// The predictive law's model along its predicted trajectory (real-time iteration): each
/// cycle the inputs of the last solution, shifted by a sample, are run through the plant's
/// nonlinear model from the estimate, and every stage of the program is that model
/// linearised (by forward differences) about its point of the run. The cost, the terminal
/// cost (the DARE solution about upright) and the limits stay those of the program.
#[derive(Debug, Clone)]
pub struct Relinearisation {
    model: NonlinearPrediction,
    /// Samples per stage of the program.
    stage_samples: Vec<usize>,
    /// Index of the integrated position in the plant state.
    position_index: usize,
    sample_period_s: f64,
    /// Workspace: the stages' models, the nominal inputs and the points of the run.
    stages: Vec<StageModel>,
    inputs: Vec<f64>,
}

/// Relative step of the forward differences.
const DIFFERENCE_STEP: f64 = 1e-6;

impl Relinearisation {
    /// Relinearise `model` (one sample of the plant) for a program with `stage_samples`.
    pub fn new(
        model: NonlinearPrediction,
        stage_samples: Vec<usize>,
        position_index: usize,
        sample_period_s: f64,
    ) -> Self {
        Relinearisation {
            model,
            stage_samples,
            position_index,
            sample_period_s,
            stages: Vec::new(),
            inputs: Vec::new(),
        }
    }

    /// One stage of the program's state `[x − x_ref; u_prev if in_flight; z if integral]`
    /// over `samples` samples with the input `u` held: the command in flight acts first, the
    /// new one after it.
    fn stage(
        &self,
        xi: &DVector<f64>,
        u: f64,
        samples: usize,
        reference: &DVector<f64>,
        layout: (bool, bool),
    ) -> DVector<f64> {
        let (in_flight, integral) = layout;
        let n = reference.len().min(plant::STATE_DIM);
        let mut next = xi.clone();
        for _ in 0..samples {
            let mut x = plant::State::default();
            for (i, v) in x.iter_mut().enumerate().take(n) {
                *v = next[i] + reference[i];
            }
            let acting = if in_flight { next[n] } else { u };
            let z = next.get(n + usize::from(in_flight)).copied();
            let position_error = next[self.position_index];
            let x = self.model.predict(&x, acting);
            for i in 0..n {
                next[i] = x[i] - reference[i];
            }
            if in_flight {
                next[n] = u;
            }
            if integral && let Some(z) = z {
                next[n + usize::from(in_flight)] = z + self.sample_period_s * position_error;
            }
        }
        next
    }

    /// The stages' models along the run of the nominal inputs (`self.inputs`, one per stage)
    /// from `xi`.
    fn linearise(
        &mut self,
        xi: &DVector<f64>,
        reference: &DVector<f64>,
        layout: (bool, bool),
    ) -> &[StageModel] {
        let m = xi.len();
        let mut point = xi.clone();
        self.stages.clear();
        for (k, &samples) in self.stage_samples.iter().enumerate() {
            let u = self.inputs[k];
            let value = self.stage(&point, u, samples, reference, layout);
            let mut f = DMatrix::zeros(m, m);
            for j in 0..m {
                let h = DIFFERENCE_STEP * point[j].abs().max(1.0);
                let mut moved = point.clone();
                moved[j] += h;
                let column = (self.stage(&moved, u, samples, reference, layout) - &value) / h;
                f.set_column(j, &column);
            }
            let h = DIFFERENCE_STEP * u.abs().max(1.0);
            let g = (self.stage(&point, u + h, samples, reference, layout) - &value) / h;
            let offset = &value - &f * &point - &g * u;
            self.stages.push(StageModel {
                f,
                g: DMatrix::from_column_slice(m, 1, g.as_slice()),
                offset,
            });
            point = value;
        }
        &self.stages
    }
}

impl Predictive {
    /// The predictive part over `programs` (by the angle of their linearisation, at least
    /// one), whose state is `[x − x_ref; u_prev if in_flight; z if integral]`, the pendulum
    /// angle at `angle_index` of x; every `fail_every`-th solve counts as failed (0: never).
    pub fn new(
        programs: Vec<(f64, Mpc)>,
        states: usize,
        angle_index: usize,
        in_flight: bool,
        integral: bool,
        fail_every: u32,
    ) -> Self {
        let size = states + usize::from(in_flight) + usize::from(integral);
        Predictive {
            programs,
            angle_index,
            in_flight,
            integral,
            fail_every,
            solves: 0,
            xi: DVector::zeros(size),
            relinearisation: None,
        }
    }

    /// This predictive part with its first program solved along the plant's nonlinear model
    /// (see [`Relinearisation`]); the other programs are not used then.
    #[must_use]
    pub fn relinearised(mut self, relinearisation: Relinearisation) -> Self {
        self.relinearisation = Some(relinearisation);
        self
    }

    /// Solve for the program's state `self.xi`: along the nonlinear model about the last
    /// solution's inputs when relinearising (about the program's own solution when there is
    /// no last one), else the program of the linearisation nearest `angle`.
    fn solve(&mut self, angle: f64, u_previous: f64, reference: &DVector<f64>) -> Solve {
        let layout = (self.in_flight, self.integral);
        let Some(r) = self.relinearisation.as_mut() else {
            let program = self
                .programs
                .iter_mut()
                .min_by(|a, b| (a.0 - angle).abs().total_cmp(&(b.0 - angle).abs()))
                .map(|(_, mpc)| mpc);
            return match program {
                Some(mpc) => mpc.solve(&self.xi, u_previous, reference.as_slice()),
                None => Solve::Failed { iterations: 0 },
            };
        };
        let Some((_, mpc)) = self.programs.first_mut() else {
            return Solve::Failed { iterations: 0 };
        };
        let stages = r.stage_samples.len();
        let fresh = mpc.inputs().len() != stages;
        let mut spent = 0;
        if fresh {
            match mpc.solve(&self.xi, u_previous, reference.as_slice()) {
                Solve::Solved { iterations, .. } => spent = iterations,
                other => return other,
            }
        }
        r.inputs.clear();
        if fresh {
            // This cycle's own solution.
            r.inputs.extend_from_slice(mpc.inputs());
        } else {
            // The last solution one sample on: its inputs from the second, the last held.
            r.inputs.extend_from_slice(&mpc.inputs()[1..]);
            r.inputs.push(mpc.inputs()[stages - 1]);
        }
        let models = r.linearise(&self.xi, reference, layout);
        match mpc.solve_along(&self.xi, u_previous, reference.as_slice(), models) {
            Solve::Solved { u, iterations } => Solve::Solved {
                u,
                iterations: iterations + spent,
            },
            Solve::Capped { iterations } => Solve::Capped {
                iterations: iterations + spent,
            },
            Solve::Failed { iterations } => Solve::Failed {
                iterations: iterations + spent,
            },
        }
    }
}

/// What the law produced this cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LawOutput {
    /// The command after saturation.
    pub u: f64,
    /// The command before saturation.
    pub unsaturated: f64,
    /// The command hit ±U_max.
    pub saturated: bool,
    /// How the predictive law came to the command (None: the law is not predictive).
    pub mpc: Option<MpcMark>,
}

/// State feedback with integral action and saturation.
#[derive(Debug, Clone)]
pub struct Law {
    gains: Gains,
    u_max: f64,
    sample_period_s: f64,
    /// Index of the position state whose error is integrated.
    position_index: usize,
    integral: f64,
    in_flight: f64,
    /// Workspace: the state error of the latest sample.
    error: DVector<f64>,
    /// The constrained predictive law in front of the state feedback, if any.
    predictive: Option<Predictive>,
}

impl Law {
    /// A law with `gains`, clamped to ±`u_max`, integrating the error of state `position_index`.
    pub fn new(gains: Gains, u_max: f64, sample_period_s: f64, position_index: usize) -> Self {
        let error = DVector::zeros(gains.state.len());
        Law {
            gains,
            u_max,
            sample_period_s,
            position_index,
            integral: 0.0,
            in_flight: 0.0,
            error,
            predictive: None,
        }
    }

    /// This law with the predictive part in front (the state feedback its fallback), its
    /// programs' solvers built now rather than in the first cycle.
    #[must_use]
    pub fn with_predictive(mut self, mut predictive: Predictive) -> Self {
        for (_, program) in &mut predictive.programs {
            program.prepare();
        }
        self.predictive = Some(predictive);
        self
    }

    /// Whether the law is predictive.
    pub fn is_predictive(&self) -> bool {
        self.predictive.is_some()
    }

    /// The command for the estimate `x` and the reference state `reference`.
    pub fn compute(&mut self, x: &DVector<f64>, reference: &DVector<f64>) -> LawOutput {
        self.error.copy_from(x);
        self.error -= reference;
        let error = &self.error;
        let mut unsaturated = -self.gains.state.dot(error);
        if let Some(kd) = self.gains.delayed_input {
            unsaturated -= kd * self.in_flight;
        }
        if let Some(ki) = self.gains.integral {
            unsaturated -= ki * self.integral;
        }
        let mut mpc = None;
        if let Some(p) = self.predictive.as_mut() {
            let n = error.len();
            p.xi.rows_mut(0, n).copy_from(error);
            let mut next = n;
            if p.in_flight {
                p.xi[next] = self.in_flight;
                next += 1;
            }
            if p.integral {
                p.xi[next] = self.integral;
            }
            p.solves += 1;
            let injected = p.fail_every > 0 && p.solves % u64::from(p.fail_every) == 0;
            let angle = x.get(p.angle_index).map_or(0.0, |a| a.abs());
            let solve = if injected {
                Solve::Failed { iterations: 0 }
            } else {
                p.solve(angle, self.in_flight, reference)
            };
            mpc = Some(match solve {
                Solve::Solved { u, iterations } => {
                    unsaturated = u;
                    MpcMark::Solved { iterations }
                }
                Solve::Capped { iterations } => MpcMark::Capped { iterations },
                Solve::Failed { iterations } => MpcMark::Failed { iterations },
            });
        }
        let u = unsaturated.clamp(-self.u_max, self.u_max);
        // The program's input sits on its bound only to the solver's tolerance.
        let on_bound =
            matches!(mpc, Some(MpcMark::Solved { .. })) && u.abs() >= self.u_max * (1.0 - 1e-6);
        let saturated = u != unsaturated || on_bound;
        if self.gains.integral.is_some() && !saturated {
            self.integral += error[self.position_index] * self.sample_period_s;
        }
        self.in_flight = u;
        LawOutput {
            u,
            unsaturated,
            saturated,
            mpc,
        }
    }

    /// The command most recently computed.
    pub fn last_command(&self) -> f64 {
        self.in_flight
    }

    /// Forget the integral and the command in flight (after a stop, before a restart).
    pub fn reset(&mut self) {
        self.integral = 0.0;
        self.in_flight = 0.0;
        if let Some(p) = self.predictive.as_mut() {
            for (_, program) in &mut p.programs {
                program.forget();
            }
        }
    }

    /// The integral of the position error.
    pub fn integral(&self) -> f64 {
        self.integral
    }
}

#[cfg(test)]
mod test {
    use super::*;
    use crate::plan::plan;

    /// The plan of the default cart rig (one sample of delay) with `change` applied.
    fn cart_plan(change: impl FnOnce(&mut rig::Config)) -> crate::plan::Plan {
        let mut c = rig::Config::default();
        change(&mut c);
        c.validate().unwrap();
        plan(&c).unwrap()
    }

    /// Feed both laws the same states; the largest difference of their commands.
    fn largest_difference(a: &mut Law, b: &mut Law, states: &[[f64; 4]]) -> f64 {
        let reference = DVector::from_vec(vec![0.02, 0.0, 0.0, 0.0]);
        states
            .iter()
            .map(|x| {
                let x = DVector::from_row_slice(x);
                let (ua, ub) = (a.compute(&x, &reference), b.compute(&x, &reference));
                assert_eq!(ua.mpc, None);
                assert!(
                    matches!(ub.mpc, Some(MpcMark::Solved { .. })),
                    "{:?}",
                    ub.mpc
                );
                (ua.u - ub.u).abs()
            })
            .fold(0.0, f64::max)
    }

    const STATES: [[f64; 4]; 4] = [
        [0.01, 0.0, 0.02, 0.0],
        [-0.03, 0.05, -0.01, 0.1],
        [0.0, -0.02, 0.005, -0.05],
        [0.04, 0.0, 0.0, 0.0],
    ];

    #[test]
    fn unconstrained_mpc_with_a_long_horizon_is_the_lqr() {
        for integral in [false, true] {
            let lqr = cart_plan(|c| c.controller.integral = integral);
            let mpc = cart_plan(|c| {
                c.controller.integral = integral;
                c.controller.law = rig::Law::Mpc;
                c.controller.mpc.horizon = 200;
            });
            let d = largest_difference(&mut lqr.law(), &mut mpc.law(), &STATES);
            assert!(d < 1e-6, "integral {integral}: |u_mpc − u_lqr| up to {d}");
        }
    }

    #[test]
    fn a_plans_predictive_law_has_every_program_built_before_its_first_cycle() {
        let plan = cart_plan(|c| {
            c.controller.law = rig::Law::Mpc;
            c.controller.mpc.schedule_deg = vec![30.0];
        });
        let law = plan.law();
        let programs = &law.predictive.as_ref().expect("predictive").programs;
        assert_eq!(programs.len(), 2);
        assert!(programs.iter().all(|(_, p)| p.is_prepared()));
    }

    #[test]
    fn an_active_input_limit_is_respected_and_marked() {
        let plan = cart_plan(|c| {
            c.controller.law = rig::Law::Mpc;
            c.controller.u_max = 0.05;
            c.controller.mpc.rate_limit_per_s = Some(2.0);
        });
        let mut law = plan.law();
        let reference = DVector::zeros(4);
        let far = DVector::from_vec(vec![0.0, 0.0, 0.1, 0.0]);
        let first = law.compute(&far, &reference);
        // 2 per second is 0.02 per 10 ms sample from the command in flight (0).
        assert!((first.u.abs() - 0.02).abs() < 1e-6, "rate limit: {first:?}");
        let mut last = first;
        for _ in 0..5 {
            last = law.compute(&far, &reference);
        }
        assert!((last.u.abs() - 0.05).abs() < 1e-6, "input limit: {last:?}");
        assert!(
            last.saturated,
            "on its bound the command counts as saturated"
        );
        assert!(matches!(last.mpc, Some(MpcMark::Solved { .. })));
    }

    #[test]
    fn the_program_of_the_nearest_linearisation_runs() {
        let upright = cart_plan(|c| c.controller.law = rig::Law::Mpc);
        let scheduled = cart_plan(|c| {
            c.controller.law = rig::Law::Mpc;
            c.controller.mpc.schedule_deg = vec![30.0];
        });
        let reference = DVector::zeros(4);
        let command = |plan: &crate::plan::Plan, angle: f64| {
            let x = DVector::from_vec(vec![0.0, 0.0, angle, 0.0]);
            plan.law().compute(&x, &reference).u
        };
        // 10° is nearer 0° than 30°: the upright program; 25° is nearer 30°.
        let small = 10f64.to_radians();
        assert_eq!(command(&upright, small), command(&scheduled, small));
        let large = (-25f64).to_radians();
        let (a, b) = (command(&upright, large), command(&scheduled, large));
        assert!(
            (a - b).abs() > 1e-3,
            "the 30° model must change the command at −25°: {a} vs {b}"
        );
    }

    /// The pendulum angle at the end of a law's last plan, its inputs run through the plant's
    /// smooth nonlinear model from `x` (the command in flight 0).
    fn planned_end_angle(law: &Law, x: plant::State) -> f64 {
        let p = law.predictive.as_ref().expect("predictive");
        let model = NonlinearPrediction::new(
            super::super::estimator::PlantModel::Cart(plant::CartParams::default()).smooth(),
            0.01,
        );
        let (mut x, mut acting) = (x, 0.0);
        for &u in p.programs[0].1.inputs() {
            x = model.predict(&x, acting);
            acting = u;
        }
        x[2]
    }

    #[test]
    fn relinearised_the_program_plans_along_the_nonlinear_model() {
        let linear = cart_plan(|c| c.controller.law = rig::Law::Mpc);
        let relinearised = cart_plan(|c| {
            c.controller.law = rig::Law::Mpc;
            c.controller.mpc.relinearise = true;
        });
        let reference = DVector::zeros(4);
        // About upright the nonlinear model is the linear one: the same commands.
        let (mut a, mut b) = (linear.law(), relinearised.law());
        for x in STATES {
            let x = DVector::from_row_slice(&x);
            let (ua, ub) = (a.compute(&x, &reference).u, b.compute(&x, &reference).u);
            assert!(
                (ua - ub).abs() < 5e-3 * ua.abs().max(0.01),
                "{x:?}: {ua} vs {ub}"
            );
        }
        // From 36° the upright model overrates the cart's pull (cos φ) and its plan, run on
        // the nonlinear pendulum, leaves it far from upright; the relinearised plan (one step
        // of Newton's from the upright plan) ends far nearer.
        let tilted = [0.0, 0.0, 36f64.to_radians(), 0.0];
        let (mut a, mut b) = (linear.law(), relinearised.law());
        let x = DVector::from_row_slice(&tilted);
        let (ua, ub) = (a.compute(&x, &reference), b.compute(&x, &reference));
        assert!(matches!(ub.mpc, Some(MpcMark::Solved { .. })), "{ub:?}");
        let (end_a, end_b) = (planned_end_angle(&a, tilted), planned_end_angle(&b, tilted));
        assert!(
            end_a.abs() > 20f64.to_radians() && end_b.abs() < 15f64.to_radians(),
            "the plans end at {:.1}° (upright model) and {:.1}° (relinearised); u {} vs {}",
            end_a.to_degrees(),
            end_b.to_degrees(),
            ua.u,
            ub.u
        );
    }

    #[test]
    fn every_kth_failure_runs_the_lqr_command() {
        let lqr = cart_plan(|_| {});
        let plan = cart_plan(|c| {
            c.controller.law = rig::Law::Mpc;
            c.controller.mpc.fail_every = 3;
        });
        let mut reference_law = lqr.law();
        let mut law = plan.law();
        let reference = DVector::zeros(4);
        let mut failed = 0;
        for (i, x) in STATES.iter().cycle().take(9).enumerate() {
            let x = DVector::from_row_slice(x);
            let out = law.compute(&x, &reference);
            let want = reference_law.compute(&x, &reference);
            if (i + 1) % 3 == 0 {
                assert_eq!(
                    out.mpc,
                    Some(MpcMark::Failed { iterations: 0 }),
                    "cycle {i}"
                );
                failed += 1;
            } else {
                assert!(matches!(out.mpc, Some(MpcMark::Solved { .. })), "cycle {i}");
            }
            assert!(
                (out.u - want.u).abs() < 1e-6,
                "cycle {i}: {} vs {}",
                out.u,
                want.u
            );
        }
        assert_eq!(failed, 3);
    }

    fn law(integral: Option<f64>) -> Law {
        Law::new(
            Gains {
                state: DVector::from_vec(vec![2.0, 0.0]),
                delayed_input: Some(0.5),
                integral,
            },
            1.0,
            0.1,
            0,
        )
    }

    #[test]
    fn feedback_on_error_and_command_in_flight() {
        let mut l = law(None);
        let r = DVector::from_vec(vec![0.1, 0.0]);
        let out = l.compute(&DVector::from_vec(vec![0.0, 0.0]), &r);
        assert!((out.u - 0.2).abs() < 1e-15);
        let out = l.compute(&DVector::from_vec(vec![0.0, 0.0]), &r);
        assert!((out.u - (0.2 - 0.5 * 0.2)).abs() < 1e-15);
    }

    #[test]
    fn saturates_and_freezes_the_integral() {
        let mut l = law(Some(1.0));
        let zero = DVector::zeros(2);
        let out = l.compute(&DVector::from_vec(vec![-10.0, 0.0]), &zero);
        assert!(out.saturated);
        assert_eq!(out.u, 1.0);
        assert_eq!(out.unsaturated, 20.0);
        assert_eq!(
            l.integral(),
            0.0,
            "integral must not wind up while saturated"
        );
        l.reset();
        let out = l.compute(&DVector::from_vec(vec![-0.1, 0.0]), &zero);
        assert!(!out.saturated);
        assert!((l.integral() + 0.01).abs() < 1e-15);
        assert!((out.u - 0.2).abs() < 1e-15);
    }
}
