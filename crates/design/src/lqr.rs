//! Optimal gains: LQR, DLQR, LQI (continuous and discrete) and steady-state Kalman gains by duality.

use nalgebra::{Complex, DMatrix};

use crate::error::{DesignError, Result};
use crate::linalg::{check_finite, check_shape, check_square, eigenvalues};
use crate::riccati::{Roles, care, care_with_roles, dare, dare_with_roles};

/// A state-feedback design `u = −K x`.
#[derive(Debug, Clone, PartialEq)]
pub struct Lqr {
    /// Gain, inputs × states.
    pub k: DMatrix<f64>,
    /// Stabilising Riccati solution.
    pub x: DMatrix<f64>,
    /// Relative Riccati residual (see [`crate::care_residual`], [`crate::dare_residual`]).
    pub residual: f64,
    /// Eigenvalues of `A − BK` (continuous) or `F − GK` (discrete), by decreasing real part.
    pub closed_loop_eigenvalues: Vec<Complex<f64>>,
}

/// Continuous LQR: minimise `∫ xᵀQx + uᵀRu dt`; `K = R⁻¹BᵀX` with X from the CARE.
///
/// # Errors
/// See [`crate::care`].
pub fn lqr(a: &DMatrix<f64>, b: &DMatrix<f64>, q: &DMatrix<f64>, r: &DMatrix<f64>) -> Result<Lqr> {
    let solution = care(a, b, q, r)?;
    Ok(Lqr {
        k: solution.k,
        x: solution.x,
        residual: solution.residual,
        closed_loop_eigenvalues: solution.closed_loop_eigenvalues,
    })
}

/// Discrete LQR: minimise `Σ xᵀQx + uᵀRu`; `K = (R + GᵀXG)⁻¹GᵀXF` with X from the DARE.
///
/// # Errors
/// See [`crate::dare`].
pub fn dlqr(f: &DMatrix<f64>, g: &DMatrix<f64>, q: &DMatrix<f64>, r: &DMatrix<f64>) -> Result<Lqr> {
    let solution = dare(f, g, q, r)?;
    Ok(Lqr {
        k: solution.k,
        x: solution.x,
        residual: solution.residual,
        closed_loop_eigenvalues: solution.closed_loop_eigenvalues,
    })
}

/// Build the integrator-augmented pair for LQI; `discrete_ts` selects the discrete form.
fn integral_augmentation(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    c_int: &DMatrix<f64>,
    discrete_ts: Option<f64>,
) -> Result<(DMatrix<f64>, DMatrix<f64>)> {
    let n = check_square("A", a)?;
    check_shape("B", b, n, b.ncols())?;
    check_shape("C (integrated outputs)", c_int, c_int.nrows(), n)?;
    check_finite("C (integrated outputs)", c_int)?;
    let p = c_int.nrows();
    if p == 0 {
        return Err(DesignError::Empty {
            what: "C (integrated outputs)".to_string(),
        });
    }
    let m = b.ncols();
    let mut a_aug = DMatrix::<f64>::zeros(n + p, n + p);
    a_aug.view_mut((0, 0), (n, n)).copy_from(a);
    let mut b_aug = DMatrix::<f64>::zeros(n + p, m);
    b_aug.view_mut((0, 0), (n, m)).copy_from(b);
    match discrete_ts {
        None => a_aug.view_mut((n, 0), (p, n)).copy_from(&(-c_int)),
        Some(ts) => {
            if !(ts.is_finite() && ts > 0.0) {
                return Err(DesignError::SampleTime(ts));
            }
            a_aug.view_mut((n, 0), (p, n)).copy_from(&(-c_int * ts));
            a_aug
                .view_mut((n, n), (p, p))
                .copy_from(&DMatrix::identity(p, p));
        }
    }
    Ok((a_aug, b_aug))
}

/// Continuous LQI: LQR on `[x; z]` with `ż = r − C_int x` (integral of the tracking error of the
/// outputs selected by `c_int`, e.g. cart position or arm angle), `q` of size `(n + p)²`.
///
/// The gain is `[K_x, K_z]` and the control `u = −K_x x − K_z z`.
///
/// # Errors
/// Shape errors, and those of [`lqr`] for the augmented pair.
pub fn lqi(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    c_int: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<Lqr> {
    let (a_aug, b_aug) = integral_augmentation(a, b, c_int, None)?;
    lqr(&a_aug, &b_aug, q, r)
}

/// Discrete LQI: DLQR on `[x; z]` with `z[k+1] = z[k] + ts·(r − C_int x[k])` (forward Euler
/// integrator, as MATLAB's `lqi` for discrete models), `q` of size `(n + p)²`.
///
/// # Errors
/// `SampleTime` for a bad `ts`, shape errors, and those of [`dlqr`].
pub fn dlqi(
    f: &DMatrix<f64>,
    g: &DMatrix<f64>,
    c_int: &DMatrix<f64>,
    ts: f64,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<Lqr> {
    let (f_aug, g_aug) = integral_augmentation(f, g, c_int, Some(ts))?;
    dlqr(&f_aug, &g_aug, q, r)
}

/// A steady-state discrete Kalman filter for `x[k+1] = F x + G u + w`, `y = C x + v`.
#[derive(Debug, Clone, PartialEq)]
pub struct Kalman {
    /// Predictor gain: `x̂[k+1|k] = F x̂[k|k−1] + G u[k] + L (y[k] − C x̂[k|k−1])`, `L = F M`.
    pub l: DMatrix<f64>,
    /// Filter (current-estimate) gain: `x̂[k|k] = x̂[k|k−1] + M (y[k] − C x̂[k|k−1])`,
    /// `M = P Cᵀ (C P Cᵀ + Rn)⁻¹`.
    pub m: DMatrix<f64>,
    /// A-priori steady-state error covariance (the dual DARE's solution).
    pub p: DMatrix<f64>,
    /// A-posteriori covariance `P − M C P`.
    pub p_filtered: DMatrix<f64>,
    /// Relative residual of the dual DARE.
    pub residual: f64,
    /// Eigenvalues of the estimator `F − L C`.
    pub observer_eigenvalues: Vec<Complex<f64>>,
}

/// A steady-state continuous Kalman–Bucy filter: `x̂' = A x̂ + B u + L (y − C x̂)`.
#[derive(Debug, Clone, PartialEq)]
pub struct ContinuousKalman {
    /// Observer gain `L = P Cᵀ Rn⁻¹`.
    pub l: DMatrix<f64>,
    /// Steady-state error covariance.
    pub p: DMatrix<f64>,
    /// Relative residual of the dual CARE.
    pub residual: f64,
    /// Eigenvalues of `A − L C`.
    pub observer_eigenvalues: Vec<Complex<f64>>,
}

const KALMAN_ROLES: Roles = Roles {
    a: "Aᵀ (dual)",
    b: "Cᵀ (dual)",
    q: "process noise covariance",
    r: "Rn",
    dual: true,
};

/// Process-noise covariance in state coordinates: `G Qn Gᵀ` when the noise enters through `g`.
fn process_noise(n: usize, g: Option<&DMatrix<f64>>, qn: &DMatrix<f64>) -> Result<DMatrix<f64>> {
    match g {
        Some(g) => {
            check_shape("G (noise input)", g, n, g.ncols())?;
            check_shape("Qn", qn, g.ncols(), g.ncols())?;
            check_finite("G (noise input)", g)?;
            check_finite("Qn", qn)?;
            crate::linalg::check_psd("Qn", qn)?;
            Ok(crate::linalg::symmetrize(&(g * qn * g.transpose())))
        }
        None => {
            check_shape("Qn", qn, n, n)?;
            Ok(qn.clone())
        }
    }
}

/// Steady-state discrete Kalman gains by the dual DARE `(Fᵀ, Cᵀ, Qw, Rn)`.
///
/// `g = Some(G)`: the process noise `w = G·ŵ` with `cov(ŵ) = Qn` (noise on the inputs, Qn is
/// inputs × inputs); `g = None`: `cov(w) = Qn`, states × states. `Rn` is the measurement noise
/// covariance, outputs × outputs.
///
/// # Errors
/// Shape errors, `QNotPsd`/`RNotPd` for the covariances, `Undetectable` if an unstable mode is
/// invisible in `y`, `BoundaryMode` if a unit-circle mode is not excited by the noise, and the
/// solver errors of [`crate::dare`].
pub fn kalman_discrete(
    f: &DMatrix<f64>,
    g: Option<&DMatrix<f64>>,
    c: &DMatrix<f64>,
    qn: &DMatrix<f64>,
    rn: &DMatrix<f64>,
) -> Result<Kalman> {
    let n = check_square("F", f)?;
    check_shape("C", c, c.nrows(), n)?;
    let qw = process_noise(n, g, qn)?;
    let solution = dare_with_roles(&f.transpose(), &c.transpose(), &qw, rn, KALMAN_ROLES)?;
    let p = solution.x;
    let innovation = c * &p * c.transpose() + rn;
    let m = innovation
        .lu()
        .solve(&(c * &p))
        .ok_or_else(|| DesignError::Singular {
            what: "C P Cᵀ + Rn".to_string(),
        })?
        .transpose();
    let l = f * &m;
    let p_filtered = crate::linalg::symmetrize(&(&p - &m * c * &p));
    let observer_eigenvalues = eigenvalues(&(f - &l * c))?;
    Ok(Kalman {
        l,
        m,
        p,
        p_filtered,
        residual: solution.residual,
        observer_eigenvalues,
    })
}

/// Steady-state continuous Kalman–Bucy gain by the dual CARE `(Aᵀ, Cᵀ, Qw, Rn)`; `g` and `qn`
/// as in [`kalman_discrete`].
///
/// # Errors
/// As [`kalman_discrete`], with the solver errors of [`crate::care`].
pub fn kalman_continuous(
    a: &DMatrix<f64>,
    g: Option<&DMatrix<f64>>,
    c: &DMatrix<f64>,
    qn: &DMatrix<f64>,
    rn: &DMatrix<f64>,
) -> Result<ContinuousKalman> {
    let n = check_square("A", a)?;
    check_shape("C", c, c.nrows(), n)?;
    let qw = process_noise(n, g, qn)?;
    let solution = care_with_roles(&a.transpose(), &c.transpose(), &qw, rn, KALMAN_ROLES)?;
    let p = solution.x;
    let l = rn
        .clone()
        .lu()
        .solve(&(c * &p))
        .ok_or_else(|| DesignError::Singular {
            what: "Rn".to_string(),
        })?
        .transpose();
    let observer_eigenvalues = eigenvalues(&(a - &l * c))?;
    Ok(ContinuousKalman {
        l,
        p,
        residual: solution.residual,
        observer_eigenvalues,
    })
}
