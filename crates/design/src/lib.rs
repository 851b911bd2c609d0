//! Control design for the pendulum rig, as pure numerics on nalgebra matrices.
//!
//! Owns: the linear plant models (document 000's cart pendulum, document 001's rotary pendulum
//! as printed and as derived from its physical parameters — both from the `plant` crate's
//! parameter types — and any LTI plant from TOML), eigenvalues,
//! controllability/observability and their numerical rank, ZOH discretisation with whole or
//! fractional input delay, CARE/DARE solvers that never invert A, LQR, DLQR, LQI and
//! steady-state Kalman gains, the condensed program of constrained model predictive control
//! ([`Mpc`]), and the [`DesignReport`] the `controller design` command prints.
//!
//! Documents 000 and 001 are the two lab reports whose numbers the designs reproduce; what they
//! are, which numbers and which of their mistakes, is in `docs/sources.md` at the repository
//! root.
//!
//! Never: reads a clock, does I/O, or panics on bad input. Every failure is a [`DesignError`]
//! whose message names the problem; no function returns NaN in place of an error.
//!
//! # Methods and tolerances
//!
//! - Eigenvalues: diagonal balancing by powers of two, then nalgebra's real Schur form.
//! - Rank: SVD, singular values above `max(rows, cols)·ε·σ_max` count (MATLAB's default).
//! - ZOH: `[[F, G], [0, I]] = exp([[A, B], [0, 0]]·Ts)` by scaling and squaring with a [13/13]
//!   Padé approximant ([`expm`], checked against closed forms and nalgebra's `exp`).
//! - CARE ([`care`]): matrix sign function of the Hamiltonian (determinant-scaled Newton), X
//!   from its stable invariant subspace, then Newton–Kleinman steps in defect-correction form.
//! - DARE ([`dare`]): structure-preserving doubling algorithm, then Hewer steps in
//!   defect-correction form. Neither solver inverts A: singular and delay-augmented models work.
//! - Both return the relative residual (see [`care_residual`], [`dare_residual`]) and reject a
//!   result whose closed loop is not stable.
//! - Preconditions checked first: Q symmetric with smallest eigenvalue ≥ −100·n·ε·max|λ|, R
//!   symmetric with smallest eigenvalue > 100·m·ε·max|λ|; PBH tests on the modes that are not
//!   strictly stable (δ = 1e-6·max(1, ‖A‖_F)), a mode counting as uncontrollable when the
//!   smallest singular value of `[A − λI, B]` is below 1e-8·max(1, ‖[A, B]‖_F); a mode on the
//!   stability boundary that Q does not weight has no stabilising solution and is an error.
//!
//! ```
//! use design::{discretize, dlqr, Plant};
//! use nalgebra::DMatrix;
//!
//! let cart = Plant::cart(plant::CartParams::default())?;
//! let model = discretize(&cart, 0.01)?;
//! let q = DMatrix::from_diagonal(&nalgebra::dvector![1.0, 0.0, 1.0, 0.0]);
//! let design = dlqr(&model.f, &model.g, &q, &DMatrix::identity(1, 1))?;
//! assert!((design.k[(0, 0)] - -0.9286).abs() < 5e-5);
//! # Ok::<(), design::DesignError>(())
//! ```

mod discrete;
mod error;
mod linalg;
mod lqr;
mod mpc;
mod plant;
mod report;
mod riccati;

pub use crate::plant::{Plant, Weight};
pub use discrete::{Discrete, discretize, discretize_with_delay, zoh};
pub use error::{DesignError, Result};
pub use linalg::{Rank, ctrb, eigenvalues, expm, obsv, rank, spectral_abscissa, spectral_radius};
pub use lqr::{
    ContinuousKalman, Kalman, Lqr, dlqi, dlqr, kalman_continuous, kalman_discrete, lqi, lqr,
};
pub use mpc::{Mpc, MpcSpec, Solve, StageModel, StateLimit};
pub use report::{
    DesignOptions, DesignReport, Gain, ParameterEntry, SweepRow, format_number, report,
};
pub use riccati::{Riccati, care, care_residual, dare, dare_residual};

/// Re-exported so callers need not name nalgebra's version.
pub use nalgebra::{Complex, DMatrix, DVector};
