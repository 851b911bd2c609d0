//! Constrained linear model predictive control: the quadratic program of one sample and its
//! solution.
//!
//! Over a horizon of N stages the inputs `U = [u₀ … u_{N−1}]` minimise
//! `Σ_{k<N} sₖ·(ξₖᵀQξₖ + R·uₖ²) + ξ_Nᵀ P ξ_N` with `ξ_{k+1} = Fₖ ξₖ + Gₖ uₖ`, P the DARE
//! solution of (F, G, Q, R). A stage is one sample (`Fₖ = F`, `Gₖ = G`) or, with move blocking,
//! sₖ samples with the input held (`F^s`, `Σ_{i<s} F^i G`): the first stages are single samples,
//! the later ones blocks, so the program looks further ahead at the same size. With single
//! samples and no active constraint the first input is the DLQR command for any horizon. The
//! program is sparse: the predicted states are variables beside the inputs, tied by the model
//! as equalities, so its size grows with N and not with N². One slack ε ≥ 0 softens the state
//! limits so that the program stays feasible from any state; its weight w enters as
//! `w·(ε + ε²)`, the linear part so that the optimum keeps the limits whenever it can (a
//! quadratic penalty alone lets small violations through). Constraints: `|uₖ| ≤ u_max`,
//! `|uₖ − uₖ₋₁| ≤ rate` (u₋₁ the command in flight) and, for every [`StateLimit`] c,
//! `|c·(ξₖ + r)| ≤ limit + ε` on every predicted ξ₁ … ξ_N (r the reference ξ is the error from:
//! the cart's travel, the servo's acceleration as a combination of velocity and command in
//! flight).
//!
//! The stages' models may also be given per solve ([`Mpc::solve_along`]): the affine models
//! `ξ_{k+1} = Fₖ ξₖ + Gₖ uₖ + cₖ` of a nonlinear plant linearised along a trajectory, written
//! over the program's own in the solver's constraint matrix (same sparsity: every entry of a
//! stage's model is kept, zero or not), with the cost, the terminal cost and the limits as
//! they are.
//!
//! # Solver
//!
//! Clarabel (interior point, pure Rust, Apache-2.0): it builds on a fresh machine with cargo
//! alone and solves this program (N = 30, 5 states: 181 variables, 150 equalities, 121
//! inequalities) in 9–12 iterations. Its warm start is the data update: the solver and the
//! symbolic factorisation of its KKT system are kept from sample to sample and only b is
//! rewritten. Clarabel 0.11 takes no starting point (no primal or dual initial iterate in its
//! interface), so the shifted last solution cannot be handed over; an interior-point method
//! gains little from one anyway, as its iterates must start inside the cone. The alternatives:
//! OSQP (ADMM, warm-starts from a primal-dual point) builds its bundled C library with CMake, a
//! system package a fresh machine lacks; `quadprog` (Goldfarb–Idnani, pure Rust) is a 0.0.x
//! release of one author with no warm start.
//!
//! The compute budget is an iteration cap, not a time limit: the solve is deterministic. Never
//! reads a clock for its result (Clarabel keeps wall-clock timers for its own report, which
//! nothing here reads) and never panics on bad input.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, ZeroConeT,
};
use nalgebra::{DMatrix, DVector};

use crate::error::{DesignError, Result};
use crate::linalg::{check_finite, check_shape, check_square, symmetrize};
use crate::riccati::dare;

/// A linear limit on every predicted state: `|c·(ξₖ + r) | ≤ limit + ε` for k = 1 … N, with r
/// the reference the law regulates about (zero beyond its length) and ε the shared slack.
#[derive(Debug, Clone, PartialEq)]
pub struct StateLimit {
    /// The coefficients c (one per state of ξ).
    pub coefficients: Vec<f64>,
    /// The bound, in the units of `c·ξ`.
    pub limit: f64,
}

impl StateLimit {
    /// The limit `|ξ[index]| ≤ limit` on one state of `states`.
    pub fn on_state(states: usize, index: usize, limit: f64) -> StateLimit {
        let mut coefficients = vec![0.0; states];
        if index < states {
            coefficients[index] = 1.0;
        }
        StateLimit {
            coefficients,
            limit,
        }
    }
}

/// The constraints and budget of the predictive law.
#[derive(Debug, Clone, PartialEq)]
pub struct MpcSpec {
    /// Prediction horizon N, in stages (see `block`).
    pub horizon: usize,
    /// Samples per stage after the first `fine_stages` (move blocking: the input is held over
    /// a stage); 1 predicts every sample.
    pub block: usize,
    /// Stages of one sample at the start of the horizon when `block` > 1.
    pub fine_stages: usize,
    /// Input limit ±u_max.
    pub u_max: f64,
    /// Largest input change per sample (None: unlimited).
    pub rate_limit: Option<f64>,
    /// Soft limits on the predicted states (cart travel, servo acceleration, …).
    pub limits: Vec<StateLimit>,
    /// Weight w of the soft state constraints' slack ε, in the cost as `w·(ε + ε²)`.
    pub slack_weight: f64,
    /// Solver iterations allowed per sample.
    pub max_iterations: u32,
    /// Keep room in the program for models along a trajectory ([`Mpc::solve_along`]): every
    /// entry of a stage's model, zero or not. Without it the program holds its own model's
    /// nonzero entries alone (a smaller system to factor) and a solve along fails.
    pub trajectory_models: bool,
}

impl MpcSpec {
    /// Samples covered by each stage of the horizon.
    pub fn stage_samples(&self) -> Vec<usize> {
        (0..self.horizon)
            .map(|k| {
                if self.block <= 1 || k < self.fine_stages.max(1) {
                    1
                } else {
                    self.block
                }
            })
            .collect()
    }

    /// Samples the horizon looks ahead.
    pub fn predicted_samples(&self) -> usize {
        self.stage_samples().iter().sum()
    }
}

/// The outcome of one sample's solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Solve {
    /// Solved: the first input of the optimal sequence.
    Solved { u: f64, iterations: u32 },
    /// The iteration cap was reached first.
    Capped { iterations: u32 },
    /// The solver stopped without a solution (numerical trouble, no progress).
    Failed { iterations: u32 },
}

/// The model of one stage about a trajectory: `ξ⁺ = F ξ + G u + c`, the linearisation of a
/// nonlinear stage at a point of the trajectory (see [`Mpc::solve_along`]).
#[derive(Debug, Clone, PartialEq)]
pub struct StageModel {
    /// ∂ξ⁺/∂ξ (n × n).
    pub f: DMatrix<f64>,
    /// ∂ξ⁺/∂u (n × 1).
    pub g: DMatrix<f64>,
    /// The offset c (length n): the nonlinear stage's value at the point less `F ξ̄ + G ū`.
    pub offset: DVector<f64>,
}

/// The program of a plant and its solver, kept from sample to sample.
pub struct Mpc {
    spec: MpcSpec,
    f: DMatrix<f64>,
    /// Hessian of the cost (upper triangle) and the constraint matrix, sparse.
    hessian: CscMatrix<f64>,
    constraints: CscMatrix<f64>,
    /// Rows of the rate constraints and of the state limits in `constraints`.
    rate_row: usize,
    limit_row: usize,
    /// The cost's linear term (only on ε: the reference enters through ξ₀) and the
    /// constraints' right-hand side.
    q: Vec<f64>,
    b: Vec<f64>,
    /// Workspace: `F·ξ₀`.
    predicted: DVector<f64>,
    /// Positions in the constraint matrix's values of every stage's model entries −Fₖ (row by
    /// row, from the second stage on: the first stage's F acts on the data ξ₀) and −Gₖ.
    model_entries: Vec<Vec<usize>>,
    /// Whether the solver's constraint matrix holds a trajectory's models rather than the
    /// program's own (restored before a solve of the program's own model).
    along: bool,
    /// Workspace: the constraint matrix's values.
    values: Vec<f64>,
    /// The inputs of the last solved program, one per stage (empty after a failure).
    inputs: Vec<f64>,
    /// The solver once built (rebuilt after a clone).
    solver: Option<DefaultSolver<f64>>,
}

impl Clone for Mpc {
    fn clone(&self) -> Self {
        Mpc {
            spec: self.spec.clone(),
            f: self.f.clone(),
            hessian: self.hessian.clone(),
            constraints: self.constraints.clone(),
            rate_row: self.rate_row,
            limit_row: self.limit_row,
            q: self.q.clone(),
            b: self.b.clone(),
            predicted: self.predicted.clone(),
            model_entries: self.model_entries.clone(),
            along: false,
            values: self.values.clone(),
            inputs: Vec::new(),
            solver: None,
        }
    }
}

impl std::fmt::Debug for Mpc {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Mpc")
            .field("spec", &self.spec)
            .field("variables", &self.q.len())
            .field("constraints", &self.b.len())
            .finish_non_exhaustive()
    }
}

fn parameter(name: &str, value: f64, expected: &str) -> DesignError {
    DesignError::Parameter {
        name: name.to_string(),
        value,
        expected: expected.to_string(),
    }
}

/// The entries of `m` (its upper triangle when `upper`) as a sparse column matrix; exact zeros
/// are left out unless `kept(i, j)` (the entries a model along a trajectory rewrites).
fn sparse(m: &DMatrix<f64>, upper: bool, kept: impl Fn(usize, usize) -> bool) -> CscMatrix<f64> {
    let mut colptr = vec![0];
    let mut rowval = Vec::new();
    let mut nzval = Vec::new();
    for j in 0..m.ncols() {
        let rows = if upper { j + 1 } else { m.nrows() };
        for i in 0..rows {
            if m[(i, j)] != 0.0 || kept(i, j) {
                rowval.push(i);
                nzval.push(m[(i, j)]);
            }
        }
        colptr.push(rowval.len());
    }
    CscMatrix::new(m.nrows(), m.ncols(), colptr, rowval, nzval)
}

/// The model of a stage of `samples` samples with the input held: `(F^s, Σ_{i<s} F^i G)`.
fn held(f: &DMatrix<f64>, g: &DMatrix<f64>, samples: usize) -> (DMatrix<f64>, DMatrix<f64>) {
    let n = f.nrows();
    let mut power = DMatrix::identity(n, n);
    let mut input = DMatrix::zeros(n, 1);
    for _ in 0..samples {
        input += &power * g;
        power = f * power;
    }
    (power, input)
}

impl Mpc {
    /// The program for `ξ⁺ = F ξ + G u` (one input) with weights Q, R, terminal cost the DARE
    /// solution, under `spec`. A stage of s samples weighs its end state by s·Q and its input
    /// by s·R (the terminal state by P alone).
    ///
    /// # Errors
    /// Shape and finiteness errors, a horizon of 0, non-positive limits or weights, a limit of
    /// the wrong length, and the DARE's errors for (F, G, Q, R).
    pub fn new(
        f: &DMatrix<f64>,
        g: &DMatrix<f64>,
        q: &DMatrix<f64>,
        r: f64,
        spec: MpcSpec,
    ) -> Result<Mpc> {
        let n = check_square("F", f)?;
        check_shape("G", g, n, 1)?;
        check_shape("Q", q, n, n)?;
        check_finite("F", f)?;
        check_finite("G", g)?;
        let horizon = spec.horizon;
        if horizon == 0 {
            return Err(parameter("horizon", 0.0, "must be at least 1 stage"));
        }
        if spec.block == 0 {
            return Err(parameter("block", 0.0, "must be at least 1 sample"));
        }
        for (name, v) in [
            ("u_max", Some(spec.u_max)),
            ("rate_limit", spec.rate_limit),
            ("slack_weight", Some(spec.slack_weight)),
        ]
        .into_iter()
        .chain(spec.limits.iter().map(|l| ("state limit", Some(l.limit))))
        {
            if let Some(v) = v
                && !(v.is_finite() && v > 0.0)
            {
                return Err(parameter(name, v, "must be a finite number > 0"));
            }
        }
        for l in &spec.limits {
            if l.coefficients.len() != n || !l.coefficients.iter().all(|c| c.is_finite()) {
                return Err(parameter(
                    "state limit coefficients",
                    l.coefficients.len() as f64,
                    &format!("must be {n} finite numbers, one per state"),
                ));
            }
        }
        let rm = DMatrix::from_element(1, 1, r);
        let terminal = symmetrize(&dare(f, g, q, &rm)?.x);
        let samples = spec.stage_samples();
        let coarse = held(f, g, spec.block);

        // Variables [u₀ … u_{N−1}, ξ₁ … ξ_N, ε]; u_k at k, ξ_k at N + (k − 1)·n.
        let state = |k: usize| horizon + (k - 1) * n;
        let slack = horizon * (n + 1);
        let vars = slack + 1;
        let mut p = DMatrix::zeros(vars, vars);
        for (k, &stage) in samples.iter().enumerate() {
            p[(k, k)] = stage as f64 * r;
        }
        for k in 1..=horizon {
            let weight = if k == horizon {
                terminal.clone()
            } else {
                q * samples[k - 1] as f64
            };
            p.view_mut((state(k), state(k)), (n, n)).copy_from(&weight);
        }
        p[(slack, slack)] = spec.slack_weight;

        let equalities = horizon * n;
        let rate_row = equalities + 2 * horizon;
        let limit_row = rate_row
            + if spec.rate_limit.is_some() {
                2 * horizon
            } else {
                0
            };
        let rows = limit_row + 2 * horizon * spec.limits.len() + 1;
        let mut a = DMatrix::zeros(rows, vars);
        let mut b = vec![0.0; rows];
        // ξ_{k+1} − F_k ξ_k − G_k u_k = 0 (ξ₀ is data: its term is in b).
        for (k, &stage) in samples.iter().enumerate() {
            let row = k * n;
            let (fk, gk) = if stage == 1 {
                (f, g)
            } else {
                (&coarse.0, &coarse.1)
            };
            a.view_mut((row, state(k + 1)), (n, n))
                .copy_from(&DMatrix::identity(n, n));
            if k > 0 {
                a.view_mut((row, state(k)), (n, n)).copy_from(&(-fk));
            }
            a.view_mut((row, k), (n, 1)).copy_from(&(-gk));
        }
        for k in 0..horizon {
            a[(equalities + k, k)] = 1.0;
            a[(equalities + horizon + k, k)] = -1.0;
            b[equalities + k] = spec.u_max;
            b[equalities + horizon + k] = spec.u_max;
        }
        if let Some(rate) = spec.rate_limit {
            for k in 0..horizon {
                a[(rate_row + k, k)] = 1.0;
                a[(rate_row + horizon + k, k)] = -1.0;
                if k > 0 {
                    a[(rate_row + k, k - 1)] = -1.0;
                    a[(rate_row + horizon + k, k - 1)] = 1.0;
                }
                b[rate_row + k] = rate;
                b[rate_row + horizon + k] = rate;
            }
        }
        for (j, l) in spec.limits.iter().enumerate() {
            for k in 1..=horizon {
                let row = limit_row + 2 * horizon * j + k - 1;
                for (i, &c) in l.coefficients.iter().enumerate() {
                    a[(row, state(k) + i)] = c;
                    a[(row + horizon, state(k) + i)] = -c;
                }
                a[(row, slack)] = -1.0;
                a[(row + horizon, slack)] = -1.0;
            }
        }
        a[(rows - 1, slack)] = -1.0;
        check_finite("MPC cost", &p)?;
        check_finite("MPC constraints", &a)?;
        // Every entry of a stage's model is kept, zero or not, so that a model along a
        // trajectory can be written over it: the rows of stage k, the columns of ξ_k and u_k.
        let model_entry = |i: usize, j: usize| {
            spec.trajectory_models && i < equalities && {
                let k = i / n;
                j == k || (k > 0 && (state(k)..state(k) + n).contains(&j))
            }
        };
        let constraints = sparse(&a, false, model_entry);
        let position = |i: usize, j: usize| {
            let column = constraints.colptr[j]..constraints.colptr[j + 1];
            column.start + constraints.rowval[column].partition_point(|&r| r < i)
        };
        let model_entries = (0..horizon)
            .map(|k| {
                let mut entries = Vec::with_capacity(n * (n + 1));
                if k > 0 {
                    for i in 0..n {
                        entries.extend((0..n).map(|j| position(k * n + i, state(k) + j)));
                    }
                }
                entries.extend((0..n).map(|i| position(k * n + i, k)));
                entries
            })
            .collect();
        Ok(Mpc {
            f: f.clone(),
            hessian: sparse(&p, true, |_, _| false),
            values: constraints.nzval.clone(),
            constraints,
            model_entries,
            along: false,
            inputs: Vec::new(),
            rate_row,
            limit_row,
            q: {
                // A linear term on ε besides the quadratic one makes the penalty exact: no
                // violation is cheap, however small.
                let mut q = vec![0.0; vars];
                q[slack] = spec.slack_weight;
                q
            },
            b,
            predicted: DVector::zeros(n),
            solver: None,
            spec,
        })
    }

    /// The program's constraints and budget.
    pub fn spec(&self) -> &MpcSpec {
        &self.spec
    }

    /// Build the solver, unless built, and solve once: the setup (the symbolic factorisation
    /// of the program) costs far more than a solve, tens of milliseconds on a slow host, and
    /// so does a first solve, which touches its memory and runs its code for the first time
    /// (100 ms on a software-emulated VM, against 7 ms for the solves after it). A loop
    /// prepares before its first cycle; the interior-point method starts every solve afresh,
    /// so the solve here changes no later result. A clone prepares again. False if the solver
    /// cannot be built (every solve then fails).
    pub fn prepare(&mut self) -> bool {
        if self.solver.is_none() {
            self.solver = self.build_solver();
            if let Some(solver) = self.solver.as_mut() {
                solver.solve();
            }
        }
        self.solver.is_some()
    }

    /// A solver for the program, its right-hand side as it stands.
    fn build_solver(&self) -> Option<DefaultSolver<f64>> {
        let settings = DefaultSettingsBuilder::default()
            .verbose(false)
            .presolve_enable(false)
            .max_iter(self.spec.max_iterations)
            .build()
            .ok()?;
        let equalities = self.f.nrows() * self.spec.horizon;
        let cones = [
            ZeroConeT(equalities),
            NonnegativeConeT(self.b.len() - equalities),
        ];
        DefaultSolver::new(
            &self.hessian,
            &self.q,
            &self.constraints,
            &self.b,
            &cones,
            settings,
        )
        .ok()
    }

    /// Whether the solver is built ([`Mpc::prepare`]).
    pub fn is_prepared(&self) -> bool {
        self.solver.is_some()
    }

    /// Solve for the state `xi` (length n), the command in flight `u_previous` and the
    /// reference `reference` that ξ is the error from (its first entries; the limits hold on
    /// `ξ + reference`): the first input, or why there is none.
    pub fn solve(&mut self, xi: &DVector<f64>, u_previous: f64, reference: &[f64]) -> Solve {
        self.solve_over(xi, u_previous, reference, None)
    }

    /// Solve as [`Mpc::solve`] with the stages' models along a trajectory instead of the
    /// program's own (one per stage, each of the program's shape); the cost, the terminal cost
    /// and the limits stay. Real-time iteration: one program per sample about the trajectory
    /// the last solution predicts.
    pub fn solve_along(
        &mut self,
        xi: &DVector<f64>,
        u_previous: f64,
        reference: &[f64],
        stages: &[StageModel],
    ) -> Solve {
        self.solve_over(xi, u_previous, reference, Some(stages))
    }

    /// The inputs of the last solved program, one per stage (empty before the first solution
    /// and after a solve that did not end in one).
    pub fn inputs(&self) -> &[f64] {
        &self.inputs
    }

    /// Forget the last solution ([`Mpc::inputs`] empty until the next).
    pub fn forget(&mut self) {
        self.inputs.clear();
    }

    fn solve_over(
        &mut self,
        xi: &DVector<f64>,
        u_previous: f64,
        reference: &[f64],
        stages: Option<&[StageModel]>,
    ) -> Solve {
        self.inputs.clear();
        let horizon = self.spec.horizon;
        let n = self.f.nrows();
        if xi.len() != n
            || reference.len() > n
            || !xi.iter().all(|v| v.is_finite())
            || !u_previous.is_finite()
            || !reference.iter().all(|v| v.is_finite())
        {
            return Solve::Failed { iterations: 0 };
        }
        if let Some(stages) = stages {
            let fits = |m: &StageModel| {
                m.f.shape() == (n, n)
                    && m.g.shape() == (n, 1)
                    && m.offset.len() == n
                    && m.f
                        .iter()
                        .chain(m.g.iter())
                        .chain(m.offset.iter())
                        .all(|v| v.is_finite())
            };
            if !self.spec.trajectory_models || stages.len() != horizon || !stages.iter().all(fits) {
                return Solve::Failed { iterations: 0 };
            }
            // ξ₁ − G₀ u₀ = F₀ ξ₀ + c₀; ξ_{k+1} − F_k ξ_k − G_k u_k = c_k.
            self.predicted.gemv(1.0, &stages[0].f, xi, 0.0);
            self.predicted += &stages[0].offset;
            self.b[..n].copy_from_slice(self.predicted.as_slice());
            for (k, (stage, entries)) in stages.iter().zip(&self.model_entries).enumerate() {
                if k > 0 {
                    self.b[k * n..(k + 1) * n].copy_from_slice(stage.offset.as_slice());
                }
                let f = stage.f.transpose();
                let model = if k > 0 { f.as_slice() } else { &[] };
                for (&entry, &v) in entries.iter().zip(model.iter().chain(stage.g.iter())) {
                    self.values[entry] = -v;
                }
            }
        } else {
            // ξ₁ − G u₀ = F ξ₀ (the later stages' rows are zero and stay so).
            self.predicted.gemv(1.0, &self.f, xi, 0.0);
            self.b[..n].copy_from_slice(self.predicted.as_slice());
            if self.along {
                self.values.copy_from_slice(&self.constraints.nzval);
            }
        }
        if let Some(rate) = self.spec.rate_limit {
            // u₀ − u₋₁ ≤ rate and u₋₁ − u₀ ≤ rate.
            self.b[self.rate_row] = rate + u_previous;
            self.b[self.rate_row + horizon] = rate - u_previous;
        }
        for (j, l) in self.spec.limits.iter().enumerate() {
            let offset: f64 = l
                .coefficients
                .iter()
                .zip(reference)
                .map(|(c, r)| c * r)
                .sum();
            let row = self.limit_row + 2 * horizon * j;
            for k in 0..horizon {
                self.b[row + k] = l.limit - offset;
                self.b[row + horizon + k] = l.limit + offset;
            }
        }
        self.prepare();
        let Some(solver) = self.solver.as_mut() else {
            return Solve::Failed { iterations: 0 };
        };
        if stages.is_some() || self.along {
            if solver.update_A(&self.values).is_err() {
                return Solve::Failed { iterations: 0 };
            }
            self.along = stages.is_some();
        }
        if solver.update_b(&self.b).is_err() {
            return Solve::Failed { iterations: 0 };
        }
        solver.solve();
        let iterations = solver.info.iterations;
        match solver.solution.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {
                let u = solver.solution.x[0];
                if u.is_finite() {
                    self.inputs.extend_from_slice(&solver.solution.x[..horizon]);
                    Solve::Solved { u, iterations }
                } else {
                    Solve::Failed { iterations }
                }
            }
            SolverStatus::MaxIterations => Solve::Capped { iterations },
            _ => Solve::Failed { iterations },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Plant, discretize, dlqr};

    fn cart() -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>) {
        let plant = Plant::cart(plant::CartParams::default()).unwrap();
        let model = discretize(&plant, 0.01).unwrap().with_input_delay(1);
        let mut q = DMatrix::zeros(5, 5);
        q[(0, 0)] = 1.0;
        q[(2, 2)] = 1.0;
        (model.f, model.g, q)
    }

    fn spec(horizon: usize) -> MpcSpec {
        MpcSpec {
            horizon,
            u_max: 10.0,
            rate_limit: None,
            block: 1,
            fine_stages: 0,
            limits: Vec::new(),
            slack_weight: 1e6,
            max_iterations: 50,
            trajectory_models: false,
        }
    }

    #[test]
    fn unconstrained_equals_the_dlqr_command() {
        let (f, g, q) = cart();
        let k = dlqr(&f, &g, &q, &DMatrix::identity(1, 1)).unwrap().k;
        for horizon in [5, 40] {
            let mut mpc = Mpc::new(&f, &g, &q, 1.0, spec(horizon)).unwrap();
            for xi in [
                DVector::from_vec(vec![0.05, 0.0, 0.02, 0.0, 0.0]),
                DVector::from_vec(vec![-0.1, 0.1, -0.03, 0.2, 0.3]),
            ] {
                let lqr = -(&k * &xi)[0];
                assert!(lqr.abs() < 10.0, "the test state must not saturate: {lqr}");
                let Solve::Solved { u, .. } = mpc.solve(&xi, xi[4], &[]) else {
                    panic!("no solution");
                };
                assert!((u - lqr).abs() < 1e-6, "N = {horizon}: {u} vs LQR {lqr}");
            }
        }
    }

    #[test]
    fn a_prepared_program_solves_as_one_built_at_its_first_solve() {
        let (f, g, q) = cart();
        let mut lazy = Mpc::new(&f, &g, &q, 1.0, spec(20)).unwrap();
        let mut prepared = lazy.clone();
        assert!(!prepared.is_prepared());
        assert!(prepared.prepare() && prepared.is_prepared());
        assert!(!prepared.clone().is_prepared(), "a clone builds its own");
        for xi in [
            DVector::from_vec(vec![0.05, 0.0, 0.3, 0.0, 0.0]),
            DVector::from_vec(vec![-0.1, 0.1, -0.03, 0.2, 0.3]),
        ] {
            let (a, b) = (lazy.solve(&xi, xi[4], &[]), prepared.solve(&xi, xi[4], &[]));
            match (a, b) {
                (Solve::Solved { u: ua, .. }, Solve::Solved { u: ub, .. }) => {
                    assert!((ua - ub).abs() < 1e-9, "{ua} vs {ub}");
                }
                other => panic!("{other:?}"),
            }
        }
    }

    #[test]
    fn the_input_and_rate_limits_hold() {
        let (f, g, q) = cart();
        let xi = DVector::from_vec(vec![0.0, 0.0, 0.3, 0.0, 0.0]);
        let k = dlqr(&f, &g, &q, &DMatrix::identity(1, 1)).unwrap().k;
        let lqr = -(&k * &xi)[0];
        assert!(
            lqr.abs() > 1.1,
            "the LQR must ask for more than the limit: {lqr}"
        );
        let tight = MpcSpec {
            u_max: 1.0,
            ..spec(30)
        };
        let mut mpc = Mpc::new(&f, &g, &q, 1.0, tight).unwrap();
        let Solve::Solved { u, .. } = mpc.solve(&xi, 0.0, &[]) else {
            panic!("no solution");
        };
        assert!((u.abs() - 1.0).abs() < 1e-6, "input limit: {u} (LQR {lqr})");
        let limited = MpcSpec {
            u_max: 2.0,
            rate_limit: Some(0.1),
            ..spec(30)
        };
        let mut mpc = Mpc::new(&f, &g, &q, 1.0, limited).unwrap();
        let Solve::Solved { u, .. } = mpc.solve(&xi, 0.0, &[]) else {
            panic!("no solution");
        };
        // The LQR asks for more than 0.1 from rest; the rate limit binds.
        assert!((u.abs() - 0.1).abs() < 1e-6, "rate limit: {u}");
        let Solve::Solved { u, .. } = mpc.solve(&xi, 1.95, &[]) else {
            panic!("no solution");
        };
        assert!(
            (1.85 - 1e-7..=2.0 + 1e-7).contains(&u),
            "input and rate limit from 1.95: {u}"
        );
    }

    /// Run `law` in closed loop on the model from `xi` for 3 s: the peak |x|.
    fn peak_position(
        f: &DMatrix<f64>,
        g: &DMatrix<f64>,
        mut xi: DVector<f64>,
        mut law: impl FnMut(&DVector<f64>) -> f64,
    ) -> f64 {
        let mut peak: f64 = 0.0;
        for _ in 0..300 {
            let u = law(&xi);
            xi = f * &xi + g * u;
            peak = peak.max(xi[0].abs());
        }
        peak
    }

    #[test]
    fn the_position_limit_holds_in_closed_loop() {
        let (f, g, q) = cart();
        let k = dlqr(&f, &g, &q, &DMatrix::identity(1, 1)).unwrap().k;
        // The cart runs at 0.5 m/s towards a limit 0.1 m away.
        let start = DVector::from_vec(vec![0.0, 0.5, 0.0, 0.0, 0.5]);
        let lqr = peak_position(&f, &g, start.clone(), |xi| {
            (-(&k * xi)[0]).clamp(-10.0, 10.0)
        });
        assert!(
            lqr > 0.12,
            "the LQR must overrun the limit for the test to mean anything: {lqr}"
        );
        let mut mpc = Mpc::new(
            &f,
            &g,
            &q,
            1.0,
            MpcSpec {
                limits: vec![StateLimit::on_state(5, 0, 0.1)],
                ..spec(60)
            },
        )
        .unwrap();
        let peak = peak_position(&f, &g, start.clone(), |xi| {
            match mpc.solve(xi, xi[4], &[]) {
                Solve::Solved { u, .. } => u,
                other => panic!("{other:?}"),
            }
        });
        assert!(peak <= 0.1 + 1e-3, "MPC peak |x| {peak} m, LQR {lqr} m");
        // About a reference at −0.02 m the limit is 0.12 m away in error coordinates: the cart
        // may run further than before, and no further than that.
        let shifted = peak_position(&f, &g, start, |xi| match mpc.solve(xi, xi[4], &[-0.02]) {
            Solve::Solved { u, .. } => u,
            other => panic!("{other:?}"),
        });
        assert!(
            shifted > peak + 0.01 && shifted <= 0.12 + 1e-3,
            "peak |x − r| {shifted} m about r = −0.02 m, {peak} m about 0"
        );
    }

    #[test]
    fn a_limit_on_a_state_combination_holds() {
        let (f, g, q) = cart();
        // From rest the command in flight u₀ and the velocity ξ₁[1] = 0 (the previous command
        // was 0): |u₀ − ẋ₁| ≤ 0.6 bounds the first command, as the servo's acceleration limit
        // 60 m/s² (T = 10 ms, K = 1) would.
        let xi = DVector::from_vec(vec![0.0, 0.0, 0.3, 0.0, 0.0]);
        let mut coefficients = vec![0.0; 5];
        coefficients[1] = -1.0;
        coefficients[4] = 1.0;
        let mut mpc = Mpc::new(
            &f,
            &g,
            &q,
            1.0,
            MpcSpec {
                limits: vec![StateLimit {
                    coefficients,
                    limit: 0.6,
                }],
                ..spec(30)
            },
        )
        .unwrap();
        let Solve::Solved { u, .. } = mpc.solve(&xi, 0.0, &[]) else {
            panic!("no solution");
        };
        let k = dlqr(&f, &g, &q, &DMatrix::identity(1, 1)).unwrap().k;
        let lqr = -(&k * &xi)[0];
        assert!(lqr.abs() > 0.7, "the LQR must ask for more: {lqr}");
        assert!((u.abs() - 0.6).abs() < 1e-6, "acceleration limit: {u}");
    }

    /// The program's own stage models, as models along a trajectory.
    fn own_stages(f: &DMatrix<f64>, g: &DMatrix<f64>, spec: &MpcSpec) -> Vec<StageModel> {
        spec.stage_samples()
            .into_iter()
            .map(|samples| {
                let (f, g) = held(f, g, samples);
                let offset = DVector::zeros(f.nrows());
                StageModel { f, g, offset }
            })
            .collect()
    }

    fn solved(s: Solve) -> f64 {
        match s {
            Solve::Solved { u, .. } => u,
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn along_its_own_model_a_program_solves_as_itself() {
        let (f, g, q) = cart();
        let blocked = MpcSpec {
            block: 5,
            fine_stages: 4,
            limits: vec![StateLimit::on_state(5, 0, 0.1)],
            trajectory_models: true,
            ..spec(20)
        };
        let stages = own_stages(&f, &g, &blocked);
        let mut mpc = Mpc::new(&f, &g, &q, 1.0, blocked).unwrap();
        for xi in [
            DVector::from_vec(vec![0.05, 0.0, 0.3, 0.0, 0.0]),
            DVector::from_vec(vec![-0.08, 0.1, -0.2, 0.4, 0.3]),
        ] {
            let own = solved(mpc.solve(&xi, xi[4], &[0.01]));
            let inputs = mpc.inputs().to_vec();
            assert_eq!(inputs.len(), 20);
            assert_eq!(inputs[0], own);
            let along = solved(mpc.solve_along(&xi, xi[4], &[0.01], &stages));
            assert!((along - own).abs() < 1e-7, "{along} vs {own}");
            assert!(
                mpc.inputs()
                    .iter()
                    .zip(&inputs)
                    .all(|(a, b)| (a - b).abs() < 1e-6),
                "every input alike"
            );
            // Along a model twice as strong the program asks for less, and the next solve of
            // its own model is again its own.
            let stronger: Vec<StageModel> = stages
                .iter()
                .map(|s| StageModel {
                    g: &s.g * 2.0,
                    ..s.clone()
                })
                .collect();
            let weaker_input = solved(mpc.solve_along(&xi, xi[4], &[0.01], &stronger));
            assert!(
                weaker_input.abs() < 0.75 * own.abs(),
                "{weaker_input} vs {own}"
            );
            let again = solved(mpc.solve(&xi, xi[4], &[0.01]));
            assert!(
                (again - own).abs() < 1e-9,
                "{again} vs {own}: the model is restored"
            );
        }
    }

    #[test]
    fn the_first_stages_offset_moves_the_predicted_state() {
        let (f, g, q) = cart();
        let along = MpcSpec {
            trajectory_models: true,
            ..spec(30)
        };
        let mut mpc = Mpc::new(&f, &g, &q, 1.0, along).unwrap();
        let mut stages = own_stages(&f, &g, mpc.spec());
        let xi = DVector::from_vec(vec![0.02, 0.0, 0.1, 0.0, 0.0]);
        let delta = DVector::from_vec(vec![0.0, 0.05, -0.04, 0.1, 0.0]);
        stages[0].offset = &f * &delta;
        let along = solved(mpc.solve_along(&xi, 0.0, &[], &stages));
        let shifted = solved(mpc.solve(&(&xi + &delta), 0.0, &[]));
        assert!((along - shifted).abs() < 1e-7, "{along} vs {shifted}");
        assert!((shifted - solved(mpc.solve(&xi, 0.0, &[]))).abs() > 1e-3);
    }

    #[test]
    fn stage_models_of_the_wrong_shape_or_count_fail() {
        let (f, g, q) = cart();
        let along = MpcSpec {
            trajectory_models: true,
            ..spec(10)
        };
        let mut plain = Mpc::new(&f, &g, &q, 1.0, spec(10)).unwrap();
        let mut mpc = Mpc::new(&f, &g, &q, 1.0, along).unwrap();
        let stages = own_stages(&f, &g, mpc.spec());
        let xi = DVector::from_vec(vec![0.02, 0.0, 0.1, 0.0, 0.0]);
        assert_eq!(
            plain.solve_along(&xi, 0.0, &[], &stages),
            Solve::Failed { iterations: 0 },
            "a program without room for them takes no models"
        );
        let mut nan = stages.clone();
        nan[3].offset[1] = f64::NAN;
        let mut narrow = stages.clone();
        narrow[9].g = DMatrix::zeros(4, 1);
        for bad in [&stages[..9], &nan[..], &narrow[..]] {
            assert_eq!(
                mpc.solve_along(&xi, 0.0, &[], bad),
                Solve::Failed { iterations: 0 }
            );
            assert!(mpc.inputs().is_empty());
        }
        assert!(mpc.solve_along(&xi, 0.0, &[], &stages) != Solve::Failed { iterations: 0 });
        mpc.forget();
        assert!(mpc.inputs().is_empty());
    }

    #[test]
    fn move_blocking_looks_further_ahead() {
        let spec_blocked = MpcSpec {
            block: 5,
            fine_stages: 4,
            ..spec(20)
        };
        assert_eq!(
            spec_blocked.stage_samples(),
            [vec![1; 4], vec![5; 16]].concat()
        );
        assert_eq!(spec_blocked.predicted_samples(), 84);
        // A stage of s samples is the model applied s times with the input held.
        let (f, g, _) = cart();
        let (fs, gs) = held(&f, &g, 3);
        let xi = DVector::from_vec(vec![0.1, -0.2, 0.05, 0.3, 0.4]);
        let mut stepped = xi.clone();
        for _ in 0..3 {
            stepped = &f * &stepped + &g * 0.7;
        }
        let direct = &fs * &xi + &gs * 0.7;
        assert!((direct - stepped).amax() < 1e-12);
    }

    #[test]
    fn a_tiny_budget_caps_and_bad_input_fails() {
        let (f, g, q) = cart();
        let mut mpc = Mpc::new(
            &f,
            &g,
            &q,
            1.0,
            MpcSpec {
                max_iterations: 1,
                limits: vec![StateLimit::on_state(5, 0, 0.1)],
                ..spec(30)
            },
        )
        .unwrap();
        let xi = DVector::from_vec(vec![0.09, 0.4, 0.1, 0.0, 0.4]);
        assert_eq!(mpc.solve(&xi, 0.4, &[]), Solve::Capped { iterations: 1 });
        let nan = DVector::from_vec(vec![f64::NAN, 0.0, 0.0, 0.0, 0.0]);
        assert_eq!(mpc.solve(&nan, 0.0, &[]), Solve::Failed { iterations: 0 });
        assert!(matches!(
            Mpc::new(&f, &g, &q, 1.0, spec(0)),
            Err(DesignError::Parameter { .. })
        ));
    }
}
