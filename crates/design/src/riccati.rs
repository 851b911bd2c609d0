//! Algebraic Riccati equations: CARE by the matrix sign function, DARE by the structure-preserving
//! doubling algorithm, both polished by Newton steps and both reporting a relative residual.
//!
//! Neither method inverts A, so singular state matrices (integrators, delay-augmented models)
//! are handled like any other.

use nalgebra::allocator::Allocator;
use nalgebra::{DMatrix, DefaultAllocator, Dim, DimMin, OMatrix, SMatrix};

use crate::error::{DesignError, Result};
use crate::linalg::{
    Modes, check_finite, check_pd, check_psd, check_shape, check_square, eigenvalues,
    lyapunov_continuous, lyapunov_discrete, spectral_abscissa, spectral_radius, symmetrize,
    uncontrollable_mode,
};

/// Iteration cap of the sign-function and doubling iterations.
const MAX_ITERATIONS: usize = 100;
/// Largest state dimension for which the O(n⁶) Kronecker Newton polish is attempted.
const MAX_POLISH_STATES: usize = 20;
/// Newton steps are attempted while the relative residual is above this.
const POLISH_BELOW: f64 = 1e-14;

/// The stabilising solution of a Riccati equation.
#[derive(Debug, Clone, PartialEq)]
pub struct Riccati {
    /// Symmetric positive semidefinite stabilising solution.
    pub x: DMatrix<f64>,
    /// Relative residual, see [`care_residual`] and [`dare_residual`].
    pub residual: f64,
    /// Iterations of the main method (sign function or doubling).
    pub iterations: usize,
    /// The LQ gain of this solution: `R⁻¹BᵀX` (CARE) or `(R + BᵀXB)⁻¹BᵀXA` (DARE).
    pub k: DMatrix<f64>,
    /// Eigenvalues of `A − BK`, by decreasing real part.
    pub closed_loop_eigenvalues: Vec<nalgebra::Complex<f64>>,
}

/// Names used in error messages: the equation's Q and R play different roles in LQR and Kalman.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Roles {
    pub a: &'static str,
    pub b: &'static str,
    pub q: &'static str,
    pub r: &'static str,
    /// Whether this is the dual (Kalman) problem: an uncontrollable unstable mode of the dual
    /// pair is an undetectable mode of (A, C).
    pub dual: bool,
}

pub(crate) const LQ_ROLES: Roles = Roles {
    a: "A",
    b: "B",
    q: "Q",
    r: "R",
    dual: false,
};

/// Validate shapes, finiteness, Q ⪰ 0, R ≻ 0, stabilisability, and that no mode on the stability
/// boundary is invisible to Q (the conditions for a unique stabilising solution).
pub(crate) fn validate(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    discrete: bool,
    roles: Roles,
) -> Result<()> {
    let n = check_square(roles.a, a)?;
    if b.ncols() == 0 {
        return Err(DesignError::Empty {
            what: roles.b.to_string(),
        });
    }
    check_shape(roles.b, b, n, b.ncols())?;
    check_shape(roles.q, q, n, n)?;
    check_shape(roles.r, r, b.ncols(), b.ncols())?;
    check_finite(roles.a, a)?;
    check_finite(roles.b, b)?;
    check_psd(roles.q, q)?;
    check_pd(roles.r, r)?;
    let modes = eigenvalues(a)?;
    if let Some(lambda) = uncontrollable_mode(a, b, &modes, discrete, Modes::NotStable)? {
        return Err(if roles.dual {
            DesignError::Undetectable {
                re: lambda.re,
                im: lambda.im,
                discrete,
                through: "C".to_string(),
            }
        } else {
            DesignError::Unstabilisable {
                re: lambda.re,
                im: lambda.im,
                discrete,
            }
        });
    }
    // A boundary mode unseen by Q is uncontrollable for (Aᵀ, Q): null(Q) = null(Q^½) for Q ⪰ 0.
    // Aᵀ has the same eigenvalues as A.
    if let Some(lambda) = uncontrollable_mode(&a.transpose(), q, &modes, discrete, Modes::Boundary)?
    {
        return Err(DesignError::BoundaryMode {
            re: lambda.re,
            im: lambda.im,
            discrete,
            invisible: if roles.dual {
                "not excited by the process noise".to_string()
            } else {
                format!("not weighted by {}", roles.q)
            },
        });
    }
    Ok(())
}

/// `R⁻¹ Bᵀ` through a linear solve.
fn r_inv_bt(b: &DMatrix<f64>, r: &DMatrix<f64>) -> Result<DMatrix<f64>> {
    r.clone()
        .lu()
        .solve(&b.transpose())
        .ok_or_else(|| DesignError::Singular {
            what: "R".to_string(),
        })
}

/// `B R⁻¹ Bᵀ` through a linear solve.
fn gain_matrix(b: &DMatrix<f64>, r: &DMatrix<f64>) -> Result<DMatrix<f64>> {
    Ok(symmetrize(&(b * r_inv_bt(b, r)?)))
}

/// The CARE's quadratic term kept in factored form, `G = B · (R⁻¹Bᵀ)`.
///
/// `XGX` is evaluated as `(XB)(R⁻¹BᵀX)`: with a large B (the cart's 444 and more) the product
/// `X·G` would lose digits to cancellation that the factored form keeps.
struct Quadratic<'a> {
    b: &'a DMatrix<f64>,
    r_inv_bt: DMatrix<f64>,
}

impl Quadratic<'_> {
    /// The gain `K = R⁻¹BᵀX`.
    fn gain(&self, x: &DMatrix<f64>) -> DMatrix<f64> {
        &self.r_inv_bt * x
    }

    /// The CARE residual `AᵀX + XA − XGX + Q` and its relative size.
    fn residual(
        &self,
        a: &DMatrix<f64>,
        q: &DMatrix<f64>,
        x: &DMatrix<f64>,
    ) -> (DMatrix<f64>, f64) {
        let atx = a.transpose() * x;
        let xgx = (x * self.b) * self.gain(x);
        let residual = &atx + atx.transpose() - &xgx + q;
        let scale = 2.0 * atx.norm() + xgx.norm() + q.norm();
        let relative = if scale == 0.0 {
            residual.norm()
        } else {
            residual.norm() / scale
        };
        (residual, relative)
    }
}

/// Relative CARE residual `‖AᵀX + XA − XBR⁻¹BᵀX + Q‖_F / (2‖AᵀX‖_F + ‖XBR⁻¹BᵀX‖_F + ‖Q‖_F)`.
///
/// # Errors
/// `Singular` if R cannot be inverted.
pub fn care_residual(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    x: &DMatrix<f64>,
) -> Result<f64> {
    let quadratic = Quadratic {
        b,
        r_inv_bt: r_inv_bt(b, r)?,
    };
    Ok(quadratic.residual(a, q, x).1)
}

/// Relative DARE residual
/// `‖AᵀXA − X − AᵀXB(R + BᵀXB)⁻¹BᵀXA + Q‖_F / (‖AᵀXA‖_F + ‖X‖_F + ‖AᵀXB(R + BᵀXB)⁻¹BᵀXA‖_F + ‖Q‖_F)`.
///
/// # Errors
/// `Singular` if `R + BᵀXB` cannot be inverted.
pub fn dare_residual(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    x: &DMatrix<f64>,
) -> Result<f64> {
    let atxa = a.transpose() * x * a;
    let btxa = b.transpose() * x * a;
    let inner = r + b.transpose() * x * b;
    let solved = inner
        .lu()
        .solve(&btxa)
        .ok_or_else(|| DesignError::Singular {
            what: "R + BᵀXB".to_string(),
        })?;
    let correction = btxa.transpose() * solved;
    let residual = &atxa - x - &correction + q;
    let scale = atxa.norm() + x.norm() + correction.norm() + q.norm();
    Ok(if scale == 0.0 {
        residual.norm()
    } else {
        residual.norm() / scale
    })
}

/// Solve the continuous algebraic Riccati equation `AᵀX + XA − XBR⁻¹BᵀX + Q = 0` for its
/// stabilising solution.
///
/// Method: the matrix sign function of the Hamiltonian `[[A, −BR⁻¹Bᵀ], [−Q, −Aᵀ]]` by the
/// determinant-scaled Newton iteration, X from its stable invariant subspace by least squares,
/// then Newton–Kleinman steps while they reduce the residual.
///
/// # Errors
/// Shapes, non-finite data, Q not PSD, R not PD, an unstabilisable or undetectable pair, no
/// convergence, or a result that does not stabilise `A − BR⁻¹BᵀX`.
pub fn care(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<Riccati> {
    care_with_roles(a, b, q, r, LQ_ROLES)
}

pub(crate) fn care_with_roles(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    roles: Roles,
) -> Result<Riccati> {
    validate(a, b, q, r, false, roles)?;
    let n = a.nrows();
    let quadratic = Quadratic {
        b,
        r_inv_bt: r_inv_bt(b, r)?,
    };
    let g = symmetrize(&(b * &quadratic.r_inv_bt));
    let q = symmetrize(q);

    let mut z = DMatrix::<f64>::zeros(2 * n, 2 * n);
    z.view_mut((0, 0), (n, n)).copy_from(a);
    z.view_mut((0, n), (n, n)).copy_from(&(-&g));
    z.view_mut((n, 0), (n, n)).copy_from(&(-&q));
    z.view_mut((n, n), (n, n)).copy_from(&(-a.transpose()));

    let mut iterations = 0;
    let mut last_change = f64::INFINITY;
    let mut scaling = true;
    let mut converged = false;
    while iterations < MAX_ITERATIONS {
        iterations += 1;
        let lu = z.clone().lu();
        let inverse = lu.try_inverse().ok_or_else(|| DesignError::NoConvergence {
            solver: "CARE sign iteration (Hamiltonian has eigenvalues on the imaginary axis)"
                .to_string(),
            iterations,
            last_change,
        })?;
        let c = if scaling {
            let u = lu.u();
            let log_det: f64 = (0..2 * n).map(|i| u[(i, i)].abs().ln()).sum();
            (log_det / (2 * n) as f64).exp()
        } else {
            1.0
        };
        let next = (&z / c + inverse * c) * 0.5;
        let change = (&next - &z).norm() / next.norm();
        z = next;
        if !change.is_finite() {
            break;
        }
        if change < 1e-2 {
            scaling = false;
        }
        if change < 1e-13 || (change < 1e-8 && change >= last_change) {
            converged = true;
            last_change = change;
            break;
        }
        last_change = change;
    }
    if !converged {
        return Err(DesignError::NoConvergence {
            solver: "CARE sign iteration".to_string(),
            iterations,
            last_change,
        });
    }

    // Stable subspace: (W + I)[I; X] = 0  ⇒  [W₁₂; W₂₂ + I] X = −[W₁₁ + I; W₂₁].
    let mut lhs = DMatrix::<f64>::zeros(2 * n, n);
    let mut rhs = DMatrix::<f64>::zeros(2 * n, n);
    lhs.view_mut((0, 0), (n, n))
        .copy_from(&z.view((0, n), (n, n)));
    lhs.view_mut((n, 0), (n, n))
        .copy_from(&(z.view((n, n), (n, n)) + DMatrix::<f64>::identity(n, n)));
    rhs.view_mut((0, 0), (n, n))
        .copy_from(&(-(z.view((0, 0), (n, n)) + DMatrix::<f64>::identity(n, n))));
    rhs.view_mut((n, 0), (n, n))
        .copy_from(&(-z.view((n, 0), (n, n))));
    let x = least_squares(lhs, &rhs).ok_or_else(|| DesignError::NoConvergence {
        solver: "CARE subspace solve".to_string(),
        iterations,
        last_change,
    })?;
    let mut x = symmetrize(&x);
    check_finite("CARE solution", &x).map_err(|_| DesignError::NoConvergence {
        solver: "CARE sign iteration".to_string(),
        iterations,
        last_change,
    })?;
    let (mut defect, mut residual) = quadratic.residual(a, &q, &x);

    // Newton–Kleinman polish in defect-correction form: Acᵀ Δ + Δ Ac + Res(X) = 0 with
    // Ac = A − GX, X ← X + Δ. The right-hand side is the small residual, so Δ carries
    // full relative accuracy even when AᵀX and XGX are large and nearly cancel.
    if n <= MAX_POLISH_STATES {
        for _ in 0..4 {
            if residual <= POLISH_BELOW {
                break;
            }
            let ac = a - b * quadratic.gain(&x);
            let Some(delta) = lyapunov_continuous(&ac, &defect) else {
                break;
            };
            let candidate = symmetrize(&(&x + delta));
            let (candidate_defect, candidate_residual) = quadratic.residual(a, &q, &candidate);
            if candidate_residual.is_nan() || candidate_residual >= residual {
                break;
            }
            x = candidate;
            defect = candidate_defect;
            residual = candidate_residual;
        }
    }

    if !residual.is_finite() || x.iter().any(|v| !v.is_finite()) {
        return Err(DesignError::Overflow {
            what: "the CARE solution".to_string(),
        });
    }
    let k = quadratic.gain(&x);
    let closed = eigenvalues(&(a - b * &k))?;
    if spectral_abscissa(&closed) >= 0.0 {
        let worst = closed[0];
        return Err(DesignError::NotStabilising {
            solver: "CARE".to_string(),
            re: worst.re,
            im: worst.im,
        });
    }
    Ok(Riccati {
        x,
        residual,
        iterations,
        k,
        closed_loop_eigenvalues: closed,
    })
}

/// Least-squares solution of an overdetermined full-column-rank system by SVD.
fn least_squares(lhs: DMatrix<f64>, rhs: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let cols = lhs.ncols();
    let svd = nalgebra::SVD::try_new(lhs, true, true, f64::EPSILON, 200 * cols.max(4))?;
    let largest = svd.singular_values.iter().fold(0.0_f64, |m, s| m.max(*s));
    let smallest = svd
        .singular_values
        .iter()
        .fold(f64::INFINITY, |m, s| m.min(*s));
    if smallest.is_nan() || smallest <= 1e3 * f64::EPSILON * largest {
        return None;
    }
    svd.solve(rhs, 0.0).ok()
}

/// Solve the discrete algebraic Riccati equation
/// `X = AᵀXA − AᵀXB(R + BᵀXB)⁻¹BᵀXA + Q` for its stabilising solution.
///
/// Method: the structure-preserving doubling algorithm (SDA) on `A`, `G = BR⁻¹Bᵀ`, `H = Q`; each
/// step inverts only `I + GH` (never singular for G, H ⪰ 0), so a singular A is fine. Hewer
/// (Newton) steps polish the result while they reduce the residual.
///
/// # Errors
/// Shapes, non-finite data, Q not PSD, R not PD, an unstabilisable or undetectable pair, no
/// convergence, or a result that does not put the eigenvalues of `A − BK` inside the unit circle.
pub fn dare(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<Riccati> {
    dare_with_roles(a, b, q, r, LQ_ROLES)
}

pub(crate) fn dare_with_roles(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    roles: Roles,
) -> Result<Riccati> {
    validate(a, b, q, r, true, roles)?;
    let n = a.nrows();
    let g0 = gain_matrix(b, r)?;
    let (mut x, iterations) = doubling(a, &g0, &symmetrize(q))?;
    let mut residual = dare_residual(a, b, q, r, &x)?;

    // Hewer (Newton) polish in defect-correction form: Acᵀ Δ Ac − Δ + Res(X) = 0 with
    // Ac = A − BK(X), X ← X + Δ.
    if n <= MAX_POLISH_STATES {
        for _ in 0..4 {
            if residual <= POLISH_BELOW {
                break;
            }
            let Ok(k) = discrete_gain(a, b, r, &x) else {
                break;
            };
            let ac = a - b * &k;
            let btxa = b.transpose() * &x * a;
            let defect = a.transpose() * &x * a - &x - btxa.transpose() * &k + q;
            let Some(delta) = lyapunov_discrete(&ac, &defect) else {
                break;
            };
            let candidate = symmetrize(&(&x + delta));
            let Ok(candidate_residual) = dare_residual(a, b, q, r, &candidate) else {
                break;
            };
            if candidate_residual.is_nan() || candidate_residual >= residual {
                break;
            }
            x = candidate;
            residual = candidate_residual;
        }
    }

    if !residual.is_finite() || x.iter().any(|v| !v.is_finite()) {
        return Err(DesignError::Overflow {
            what: "the DARE solution".to_string(),
        });
    }
    let k = discrete_gain(a, b, r, &x)?;
    let closed = eigenvalues(&(a - b * &k))?;
    if spectral_radius(&closed) >= 1.0 {
        let worst = closed
            .iter()
            .copied()
            .fold(closed[0], |w, v| if v.norm() > w.norm() { v } else { w });
        return Err(DesignError::NotStabilising {
            solver: "DARE".to_string(),
            re: worst.re,
            im: worst.im,
        });
    }
    Ok(Riccati {
        x,
        residual,
        iterations,
        k,
        closed_loop_eigenvalues: closed,
    })
}

/// The SDA recursion on any nalgebra dimension (fixed sizes run allocation-free):
/// `W = I + GₖHₖ`, `Aₖ₊₁ = AₖW⁻¹Aₖ`, `Gₖ₊₁ = Gₖ + AₖW⁻¹GₖAₖᵀ`, `Hₖ₊₁ = Hₖ + AₖᵀHₖW⁻¹Aₖ`;
/// `Hₖ → X` quadratically when the symplectic pencil has no unit-circle eigenvalues.
fn doubling_generic<D>(
    mut ak: OMatrix<f64, D, D>,
    mut gk: OMatrix<f64, D, D>,
    mut hk: OMatrix<f64, D, D>,
) -> Result<(OMatrix<f64, D, D>, usize)>
where
    D: DimMin<D, Output = D>,
    DefaultAllocator: Allocator<D, D> + Allocator<D>,
{
    let (rows, cols) = ak.shape_generic();
    let identity = OMatrix::<f64, D, D>::identity_generic(rows, cols);
    let mut last_change = f64::INFINITY;
    for iterations in 1..=MAX_ITERATIONS {
        let lu = (&identity + &gk * &hk).lu();
        let (Some(w_a), Some(w_g)) = (lu.solve(&ak), lu.solve(&gk)) else {
            return Err(DesignError::Singular {
                what: "I + GH in the doubling iteration".to_string(),
            });
        };
        let akt = ak.transpose();
        let mut h_next = &hk + &akt * &hk * &w_a;
        let mut g_next = &gk + &ak * w_g * &akt;
        symmetrize_in_place(&mut h_next);
        symmetrize_in_place(&mut g_next);
        ak = &ak * w_a;
        let h_norm = h_next.norm();
        let change = if h_norm == 0.0 {
            0.0
        } else {
            (&h_next - &hk).norm() / h_norm
        };
        hk = h_next;
        gk = g_next;
        if !change.is_finite() {
            return Err(DesignError::NoConvergence {
                solver: "DARE doubling iteration".to_string(),
                iterations,
                last_change: change,
            });
        }
        if change < 1e-14 || (change < 1e-9 && change >= last_change) {
            return Ok((hk, iterations));
        }
        last_change = change;
    }
    Err(DesignError::NoConvergence {
        solver: "DARE doubling iteration".to_string(),
        iterations: MAX_ITERATIONS,
        last_change,
    })
}

fn symmetrize_in_place<D>(m: &mut OMatrix<f64, D, D>)
where
    D: Dim,
    DefaultAllocator: Allocator<D, D>,
{
    let n = m.nrows();
    for i in 0..n {
        for j in (i + 1)..n {
            let mean = 0.5 * (m[(i, j)] + m[(j, i)]);
            m[(i, j)] = mean;
            m[(j, i)] = mean;
        }
    }
}

/// Run the doubling iteration on stack matrices for n ≤ 8, on heap matrices otherwise.
fn doubling(a: &DMatrix<f64>, g: &DMatrix<f64>, h: &DMatrix<f64>) -> Result<(DMatrix<f64>, usize)> {
    let n = a.nrows();
    macro_rules! fixed {
        ($size:literal) => {{
            let load =
                |m: &DMatrix<f64>| SMatrix::<f64, $size, $size>::from_iterator(m.iter().copied());
            let (x, iterations) = doubling_generic(load(a), load(g), load(h))?;
            Ok((DMatrix::from_iterator(n, n, x.iter().copied()), iterations))
        }};
    }
    match n {
        1 => fixed!(1),
        2 => fixed!(2),
        3 => fixed!(3),
        4 => fixed!(4),
        5 => fixed!(5),
        6 => fixed!(6),
        7 => fixed!(7),
        8 => fixed!(8),
        _ => doubling_generic(a.clone(), g.clone(), h.clone()),
    }
}

/// The discrete LQ gain `K = (R + BᵀXB)⁻¹BᵀXA`.
pub(crate) fn discrete_gain(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    r: &DMatrix<f64>,
    x: &DMatrix<f64>,
) -> Result<DMatrix<f64>> {
    let btx = b.transpose() * x;
    (r + &btx * b)
        .lu()
        .solve(&(btx * a))
        .ok_or_else(|| DesignError::Singular {
            what: "R + BᵀXB".to_string(),
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scalar_care_has_closed_form() {
        // a x + x a − x² b²/r + q = 0  ⇒  x = (a + √(a² + b² q / r)) r / b².
        let (a, b, q, r) = (2.0, 3.0, 5.0, 7.0);
        let s = care(
            &DMatrix::from_element(1, 1, a),
            &DMatrix::from_element(1, 1, b),
            &DMatrix::from_element(1, 1, q),
            &DMatrix::from_element(1, 1, r),
        )
        .unwrap();
        let exact = (a + (a * a + b * b * q / r).sqrt()) * r / (b * b);
        assert!((s.x[(0, 0)] - exact).abs() < 1e-13 * exact);
    }

    #[test]
    fn scalar_dare_has_closed_form() {
        // x = a²x − a²b²x²/(r + b²x) + q: quadratic b² x² + (r − a² r − q b²) x − q r = 0.
        let (a, b, q, r) = (1.3, 0.5, 2.0, 1.5);
        let s = dare(
            &DMatrix::from_element(1, 1, a),
            &DMatrix::from_element(1, 1, b),
            &DMatrix::from_element(1, 1, q),
            &DMatrix::from_element(1, 1, r),
        )
        .unwrap();
        let (qa, qb, qc) = (b * b, r - a * a * r - q * b * b, -q * r);
        let exact = (-qb + (qb * qb - 4.0 * qa * qc).sqrt()) / (2.0 * qa);
        assert!((s.x[(0, 0)] - exact).abs() < 1e-13 * exact);
    }

    #[test]
    fn dare_with_zero_state_matrix() {
        // A = 0: X = Q exactly, the doubling iteration must not need A⁻¹.
        let a = DMatrix::zeros(2, 2);
        let b = DMatrix::from_row_slice(2, 1, &[1.0, 0.0]);
        let q = DMatrix::identity(2, 2);
        let r = DMatrix::identity(1, 1);
        let s = dare(&a, &b, &q, &r).unwrap();
        assert!((s.x - q).norm() < 1e-15);
    }

    #[test]
    fn unstabilisable_pair_is_an_error() {
        let a = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, 2.0]);
        let b = DMatrix::from_row_slice(2, 1, &[1.0, 0.0]);
        let q = DMatrix::identity(2, 2);
        let r = DMatrix::identity(1, 1);
        let e = care(&a, &b, &q, &r).unwrap_err();
        assert!(matches!(e, DesignError::Unstabilisable { re, .. } if (re - 2.0).abs() < 1e-12));
        assert!(e.to_string().contains("not stabilisable"), "{e}");
        let e = dare(&a, &b, &q, &r).unwrap_err();
        assert!(matches!(
            e,
            DesignError::Unstabilisable { discrete: true, .. }
        ));
    }

    #[test]
    fn unweighted_integrator_is_an_error() {
        // λ = 0 carries no weight in Q: the Hamiltonian has an eigenvalue on the imaginary axis.
        let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, -1.0]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let q = DMatrix::from_row_slice(2, 2, &[0.0, 0.0, 0.0, 1.0]);
        let r = DMatrix::identity(1, 1);
        let e = care(&a, &b, &q, &r).unwrap_err();
        assert!(
            matches!(
                e,
                DesignError::BoundaryMode {
                    discrete: false,
                    ..
                }
            ),
            "{e}"
        );
        assert!(e.to_string().contains("not weighted by Q"), "{e}");
    }

    #[test]
    fn unweighted_unstable_mode_is_stabilised() {
        // An unstable mode that Q ignores is still moved (mirrored): a − b²x/r = −a.
        let s = care(
            &DMatrix::from_element(1, 1, 1.5),
            &DMatrix::from_element(1, 1, 1.0),
            &DMatrix::from_element(1, 1, 0.0),
            &DMatrix::from_element(1, 1, 1.0),
        )
        .unwrap();
        assert!((s.x[(0, 0)] - 3.0).abs() < 1e-13);
    }
}
