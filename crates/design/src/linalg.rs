//! Dense linear algebra the design needs beyond nalgebra: balanced eigenvalues, numerical rank,
//! controllability/observability matrices, the matrix exponential, PBH tests and small
//! Lyapunov solves.

use nalgebra::{Complex, DMatrix, DVector, SVD, Schur, SymmetricEigen};

use crate::error::{DesignError, Result};

/// Iteration cap handed to nalgebra's QR-type iterations (per matrix dimension).
const ITERATIONS_PER_DIMENSION: usize = 200;

/// Check that `m` has the given shape.
pub(crate) fn check_shape(what: &str, m: &DMatrix<f64>, rows: usize, cols: usize) -> Result<()> {
    if m.nrows() == rows && m.ncols() == cols {
        Ok(())
    } else {
        Err(DesignError::Dimension {
            what: what.to_string(),
            expected_rows: rows,
            expected_cols: cols,
            rows: m.nrows(),
            cols: m.ncols(),
        })
    }
}

/// Check that `m` is square and non-empty.
pub(crate) fn check_square(what: &str, m: &DMatrix<f64>) -> Result<usize> {
    if m.nrows() == 0 {
        return Err(DesignError::Empty {
            what: what.to_string(),
        });
    }
    check_shape(what, m, m.nrows(), m.nrows())?;
    Ok(m.nrows())
}

/// Check that every entry of `m` is finite.
pub(crate) fn check_finite(what: &str, m: &DMatrix<f64>) -> Result<()> {
    for c in 0..m.ncols() {
        for r in 0..m.nrows() {
            let value = m[(r, c)];
            if !value.is_finite() {
                return Err(DesignError::NonFinite {
                    what: what.to_string(),
                    row: r,
                    col: c,
                    value,
                });
            }
        }
    }
    Ok(())
}

/// Return `(m + mᵀ) / 2`.
pub(crate) fn symmetrize(m: &DMatrix<f64>) -> DMatrix<f64> {
    (m + m.transpose()) * 0.5
}

/// Largest absolute entry.
fn max_abs(m: &DMatrix<f64>) -> f64 {
    m.iter().fold(0.0, |acc, v| acc.max(v.abs()))
}

/// Check that `m` is symmetric to rounding error and return its eigenvalues (ascending).
fn symmetric_eigenvalues(what: &str, m: &DMatrix<f64>) -> Result<Vec<f64>> {
    check_square(what, m)?;
    check_finite(what, m)?;
    let asymmetry = max_abs(&(m - m.transpose()));
    if asymmetry > 1e-10 * max_abs(m).max(f64::MIN_POSITIVE) {
        return Err(DesignError::NotSymmetric {
            what: what.to_string(),
            asymmetry,
        });
    }
    let n = m.nrows();
    let eig = SymmetricEigen::try_new(symmetrize(m), f64::EPSILON, ITERATIONS_PER_DIMENSION * n)
        .ok_or_else(|| DesignError::NoConvergence {
            solver: format!("symmetric eigenvalues of {what}"),
            iterations: ITERATIONS_PER_DIMENSION * n,
            last_change: f64::NAN,
        })?;
    let mut values: Vec<f64> = eig.eigenvalues.iter().copied().collect();
    values.sort_by(f64::total_cmp);
    Ok(values)
}

/// Check that `m` is symmetric positive semidefinite.
///
/// Tolerance: the smallest eigenvalue may be negative by at most `100·n·ε·max|λ|`.
pub(crate) fn check_psd(what: &str, m: &DMatrix<f64>) -> Result<()> {
    let values = symmetric_eigenvalues(what, m)?;
    let largest = values.iter().fold(0.0_f64, |acc, v| acc.max(v.abs()));
    let min = values[0];
    if min < -100.0 * m.nrows() as f64 * f64::EPSILON * largest {
        return Err(DesignError::QNotPsd {
            what: what.to_string(),
            min_eigenvalue: min,
        });
    }
    Ok(())
}

/// Check that `m` is symmetric positive definite and numerically invertible.
///
/// Tolerance: the smallest eigenvalue must exceed `100·n·ε·max|λ|`.
pub(crate) fn check_pd(what: &str, m: &DMatrix<f64>) -> Result<()> {
    let values = symmetric_eigenvalues(what, m)?;
    let largest = values.iter().fold(0.0_f64, |acc, v| acc.max(v.abs()));
    let min = values[0];
    if min.is_nan() || min <= 100.0 * m.nrows() as f64 * f64::EPSILON * largest {
        return Err(DesignError::RNotPd {
            what: what.to_string(),
            min_eigenvalue: min,
        });
    }
    Ok(())
}

/// Diagonal similarity `D⁻¹·m·D` (powers of two) that evens out row and column norms.
///
/// Eigenvalues of badly scaled matrices (the cart's A has entries from 1 to 444) come out more
/// accurately from the balanced matrix; the powers of two make the scaling itself exact.
fn balance(m: &DMatrix<f64>) -> DMatrix<f64> {
    let n = m.nrows();
    let mut b = m.clone();
    for _sweep in 0..100 {
        let mut converged = true;
        for i in 0..n {
            let mut col = 0.0;
            let mut row = 0.0;
            for j in 0..n {
                if j != i {
                    col += b[(j, i)].abs();
                    row += b[(i, j)].abs();
                }
            }
            if col == 0.0 || row == 0.0 {
                continue;
            }
            let sum = col + row;
            let mut f = 1.0;
            let (mut c, mut r) = (col, row);
            while c < r / 2.0 {
                c *= 2.0;
                r /= 2.0;
                f *= 2.0;
            }
            while c >= r * 2.0 {
                c /= 2.0;
                r *= 2.0;
                f /= 2.0;
            }
            if (c + r) < 0.95 * sum {
                converged = false;
                for j in 0..n {
                    b[(i, j)] /= f;
                    b[(j, i)] *= f;
                }
            }
        }
        if converged {
            break;
        }
    }
    b
}

/// Eigenvalues of a square matrix, sorted by decreasing real part (then decreasing imaginary part).
///
/// The matrix is balanced first, then reduced by nalgebra's real Schur decomposition.
///
/// # Errors
/// `Dimension`/`Empty` if `m` is not square, `NonFinite` on NaN/∞, `NoConvergence` if the QR
/// iteration stalls.
pub fn eigenvalues(m: &DMatrix<f64>) -> Result<Vec<Complex<f64>>> {
    let n = check_square("matrix", m)?;
    check_finite("matrix", m)?;
    let balanced = balance(m);
    let schur = Schur::try_new(balanced, f64::EPSILON, ITERATIONS_PER_DIMENSION * n.max(4))
        .ok_or_else(|| DesignError::NoConvergence {
            solver: "Schur decomposition (eigenvalues)".to_string(),
            iterations: ITERATIONS_PER_DIMENSION * n.max(4),
            last_change: f64::NAN,
        })?;
    let mut values: Vec<Complex<f64>> = schur.complex_eigenvalues().iter().copied().collect();
    // Conjugate pairs come out with imaginary parts of equal magnitude: make them exactly so.
    for v in &mut values {
        if v.im.abs() <= 1e-14 * v.re.abs() {
            v.im = 0.0;
        }
    }
    values.sort_by(|x, y| y.re.total_cmp(&x.re).then(y.im.total_cmp(&x.im)));
    Ok(values)
}

/// Largest real part among `values` (the continuous-time stability margin).
pub fn spectral_abscissa(values: &[Complex<f64>]) -> f64 {
    values
        .iter()
        .fold(f64::NEG_INFINITY, |acc, v| acc.max(v.re))
}

/// Largest modulus among `values` (the discrete-time stability margin).
pub fn spectral_radius(values: &[Complex<f64>]) -> f64 {
    values.iter().fold(0.0, |acc, v| acc.max(v.norm()))
}

/// Numerical rank of a matrix, with what it was decided on.
#[derive(Debug, Clone, PartialEq)]
pub struct Rank {
    /// Number of singular values above `tolerance`.
    pub rank: usize,
    /// The threshold used: `max(rows, cols) · ε · σ_max` (MATLAB's `rank` default).
    pub tolerance: f64,
    /// Singular values, descending.
    pub singular_values: Vec<f64>,
}

/// Numerical rank by SVD with the tolerance `max(rows, cols) · ε · σ_max`.
///
/// # Errors
/// `NonFinite` on NaN/∞, `NoConvergence` if the SVD iteration stalls.
pub fn rank(m: &DMatrix<f64>) -> Result<Rank> {
    check_finite("matrix", m)?;
    if m.is_empty() {
        return Ok(Rank {
            rank: 0,
            tolerance: 0.0,
            singular_values: Vec::new(),
        });
    }
    let iterations = ITERATIONS_PER_DIMENSION * m.nrows().max(m.ncols()).max(4);
    let svd = SVD::try_new(m.clone(), false, false, f64::EPSILON, iterations).ok_or_else(|| {
        DesignError::NoConvergence {
            solver: "singular value decomposition (rank)".to_string(),
            iterations,
            last_change: f64::NAN,
        }
    })?;
    let mut singular_values: Vec<f64> = svd.singular_values.iter().copied().collect();
    singular_values.sort_by(|a, b| b.total_cmp(a));
    let largest = singular_values.first().copied().unwrap_or(0.0);
    let tolerance = m.nrows().max(m.ncols()) as f64 * f64::EPSILON * largest;
    let rank = singular_values.iter().filter(|s| **s > tolerance).count();
    Ok(Rank {
        rank,
        tolerance,
        singular_values,
    })
}

/// Controllability matrix `[B, AB, A²B, …, Aⁿ⁻¹B]`.
///
/// # Errors
/// `Dimension` if `a` is not square or `b` has a different number of rows.
pub fn ctrb(a: &DMatrix<f64>, b: &DMatrix<f64>) -> Result<DMatrix<f64>> {
    let n = check_square("A", a)?;
    check_shape("B", b, n, b.ncols())?;
    let m = b.ncols();
    let mut out = DMatrix::zeros(n, n * m);
    let mut block = b.clone();
    for k in 0..n {
        out.view_mut((0, k * m), (n, m)).copy_from(&block);
        block = a * &block;
    }
    Ok(out)
}

/// Observability matrix `[C; CA; CA²; …; CAⁿ⁻¹]`.
///
/// # Errors
/// `Dimension` if `a` is not square or `c` has a different number of columns.
pub fn obsv(a: &DMatrix<f64>, c: &DMatrix<f64>) -> Result<DMatrix<f64>> {
    let n = check_square("A", a)?;
    check_shape("C", c, c.nrows(), n)?;
    Ok(ctrb(&a.transpose(), &c.transpose())?.transpose())
}

/// Matrix exponential `e^M` by scaling and squaring with a [13/13] Padé approximant
/// (Higham 2005, θ₁₃ = 5.37).
///
/// # Errors
/// `NonFinite` if `m` holds NaN/∞ or the result overflows, `Singular` if the Padé denominator
/// cannot be factorised.
pub fn expm(m: &DMatrix<f64>) -> Result<DMatrix<f64>> {
    const THETA_13: f64 = 5.371_920_351_148_152;
    const B: [f64; 14] = [
        64_764_752_532_480_000.0,
        32_382_376_266_240_000.0,
        7_771_770_303_897_600.0,
        1_187_353_796_428_800.0,
        129_060_195_264_000.0,
        10_559_470_521_600.0,
        670_442_572_800.0,
        33_522_128_640.0,
        1_323_241_920.0,
        40_840_800.0,
        960_960.0,
        16_380.0,
        182.0,
        1.0,
    ];
    let n = check_square("matrix", m)?;
    check_finite("matrix", m)?;
    let norm1 = (0..n)
        .map(|c| m.column(c).iter().map(|v| v.abs()).sum::<f64>())
        .fold(0.0, f64::max);
    let squarings = if norm1 > THETA_13 {
        (norm1 / THETA_13).log2().ceil().max(0.0) as i32
    } else {
        0
    };
    let a = m * 2.0_f64.powi(-squarings);
    let identity = DMatrix::<f64>::identity(n, n);
    let a2 = &a * &a;
    let a4 = &a2 * &a2;
    let a6 = &a4 * &a2;
    let u_inner = &a6 * (&a6 * B[13] + &a4 * B[11] + &a2 * B[9])
        + &a6 * B[7]
        + &a4 * B[5]
        + &a2 * B[3]
        + &identity * B[1];
    let u = &a * u_inner;
    let v = &a6 * (&a6 * B[12] + &a4 * B[10] + &a2 * B[8])
        + &a6 * B[6]
        + &a4 * B[4]
        + &a2 * B[2]
        + &identity * B[0];
    let numerator = &v + &u;
    let denominator = &v - &u;
    let mut x = denominator
        .lu()
        .solve(&numerator)
        .ok_or_else(|| DesignError::Singular {
            what: "the Padé denominator of the matrix exponential".to_string(),
        })?;
    for _ in 0..squarings {
        x = &x * &x;
    }
    check_finite("matrix exponential", &x)?;
    Ok(x)
}

/// Tolerance used to call a mode "needs stabilising": `1e-6 · max(1, ‖A‖_F)`.
pub(crate) fn stability_margin(a: &DMatrix<f64>) -> f64 {
    1e-6 * a.norm().max(1.0)
}

/// Which modes a PBH test looks at.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Modes {
    /// Not strictly stable: continuous `Re λ ≥ −δ`, discrete `|λ| ≥ 1 − δ`.
    NotStable,
    /// On the stability boundary: continuous `|Re λ| ≤ δ`, discrete `||λ| − 1| ≤ δ`.
    Boundary,
}

/// PBH test: every selected mode `λ` among `modes` (the eigenvalues of `a`; δ from [`stability_margin`]) must leave
/// `[A − λI, B]` with full row rank; it counts as rank-deficient when its smallest singular
/// value is below `1e-8 · max(1, ‖[A, B]‖_F)`. Returns the first offending mode.
pub(crate) fn uncontrollable_mode(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    eigenvalues_of_a: &[Complex<f64>],
    discrete: bool,
    modes: Modes,
) -> Result<Option<Complex<f64>>> {
    let n = a.nrows();
    let margin = stability_margin(a);
    let scale = (a.norm_squared() + b.norm_squared()).sqrt().max(1.0);
    for &lambda in eigenvalues_of_a {
        let selected = match (modes, discrete) {
            (Modes::NotStable, true) => lambda.norm() >= 1.0 - margin,
            (Modes::NotStable, false) => lambda.re >= -margin,
            (Modes::Boundary, true) => (lambda.norm() - 1.0).abs() <= margin,
            (Modes::Boundary, false) => lambda.re.abs() <= margin,
        };
        if !selected {
            continue;
        }
        let mut pencil = DMatrix::<Complex<f64>>::zeros(n, n + b.ncols());
        for r in 0..n {
            for c in 0..n {
                pencil[(r, c)] = Complex::new(a[(r, c)], 0.0);
            }
            pencil[(r, r)] -= lambda;
            for c in 0..b.ncols() {
                pencil[(r, n + c)] = Complex::new(b[(r, c)], 0.0);
            }
        }
        let iterations = ITERATIONS_PER_DIMENSION * (n + b.ncols()).max(4);
        let svd =
            SVD::try_new(pencil, false, false, f64::EPSILON, iterations).ok_or_else(|| {
                DesignError::NoConvergence {
                    solver: "singular value decomposition (PBH test)".to_string(),
                    iterations,
                    last_change: f64::NAN,
                }
            })?;
        let smallest = svd
            .singular_values
            .iter()
            .fold(f64::INFINITY, |acc, s| acc.min(*s));
        if smallest < 1e-8 * scale {
            return Ok(Some(lambda));
        }
    }
    Ok(None)
}

/// Solve the continuous Lyapunov equation `AᵀX + XA + W = 0` through its Kronecker form.
///
/// Meant for the small matrices of this crate (n ≤ 20: an n² × n² LU).
pub(crate) fn lyapunov_continuous(a: &DMatrix<f64>, w: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let n = a.nrows();
    let identity = DMatrix::<f64>::identity(n, n);
    let at = a.transpose();
    let operator = identity.kronecker(&at) + at.kronecker(&identity);
    let rhs = DVector::from_iterator(n * n, w.iter().map(|v| -v));
    let solution = operator.lu().solve(&rhs)?;
    Some(symmetrize(&DMatrix::from_column_slice(
        n,
        n,
        solution.as_slice(),
    )))
}

/// Solve the discrete Lyapunov equation `AᵀXA − X + W = 0` through its Kronecker form.
pub(crate) fn lyapunov_discrete(a: &DMatrix<f64>, w: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let n = a.nrows();
    let at = a.transpose();
    let operator = DMatrix::<f64>::identity(n * n, n * n) - at.kronecker(&at);
    let rhs = DVector::from_column_slice(w.as_slice());
    let solution = operator.lu().solve(&rhs)?;
    Some(symmetrize(&DMatrix::from_column_slice(
        n,
        n,
        solution.as_slice(),
    )))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn expm_matches_closed_forms() {
        // Rotation generator: e^{[0 w; -w 0] t} = [cos sin; -sin cos].
        let w = 3.7;
        let m = DMatrix::from_row_slice(2, 2, &[0.0, w, -w, 0.0]);
        let e = expm(&m).unwrap();
        assert!((e[(0, 0)] - w.cos()).abs() < 1e-14);
        assert!((e[(0, 1)] - w.sin()).abs() < 1e-14);
        // Nilpotent: e^N = I + N + N²/2 exactly.
        let n = DMatrix::from_row_slice(3, 3, &[0.0, 2.0, 5.0, 0.0, 0.0, 3.0, 0.0, 0.0, 0.0]);
        let e = expm(&n).unwrap();
        let exact =
            DMatrix::from_row_slice(3, 3, &[1.0, 2.0, 5.0 + 3.0, 0.0, 1.0, 3.0, 0.0, 0.0, 1.0]);
        assert!((e - exact).norm() < 1e-13);
        // Large norm forces squaring: e^{-100} e^{+6}.
        let d = DMatrix::from_row_slice(2, 2, &[-100.0, 0.0, 0.0, 6.0]);
        let e = expm(&d).unwrap();
        assert!(((e[(0, 0)] - (-100.0_f64).exp()) / (-100.0_f64).exp()).abs() < 1e-12);
        assert!(((e[(1, 1)] - 6.0_f64.exp()) / 6.0_f64.exp()).abs() < 1e-13);
    }

    #[test]
    fn expm_agrees_with_nalgebra() {
        let m = DMatrix::from_row_slice(
            4,
            4,
            &[
                0.0, 1.0, 0.0, 0.0, 0.0, -100.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 444.4, 43.6,
                0.0,
            ],
        ) * 0.01;
        let ours = expm(&m).unwrap();
        let theirs = m.exp();
        assert!((&ours - &theirs).norm() / theirs.norm() < 1e-14);
    }

    #[test]
    fn expm_rejects_nan() {
        let m = DMatrix::from_row_slice(2, 2, &[0.0, f64::NAN, 0.0, 0.0]);
        assert!(matches!(expm(&m), Err(DesignError::NonFinite { .. })));
    }

    #[test]
    fn rank_of_rank_deficient_matrix() {
        let m = DMatrix::from_row_slice(3, 3, &[1.0, 2.0, 3.0, 2.0, 4.0, 6.0, 1.0, 0.0, 1.0]);
        assert_eq!(rank(&m).unwrap().rank, 2);
        assert_eq!(rank(&DMatrix::zeros(2, 3)).unwrap().rank, 0);
    }

    #[test]
    fn eigenvalues_of_companion_matrix() {
        // (s + 1)(s² + 4) = s³ + s² + 4s + 4.
        let m = DMatrix::from_row_slice(3, 3, &[0.0, 1.0, 0.0, 0.0, 0.0, 1.0, -4.0, -4.0, -1.0]);
        let e = eigenvalues(&m).unwrap();
        assert!((e[0] - Complex::new(0.0, 2.0)).norm() < 1e-12);
        assert!((e[1] - Complex::new(0.0, -2.0)).norm() < 1e-12);
        assert!((e[2] - Complex::new(-1.0, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn psd_and_pd_checks() {
        let q = DMatrix::from_diagonal(&DVector::from_vec(vec![1.0, 0.0, 2.0]));
        assert!(check_psd("Q", &q).is_ok());
        assert!(matches!(check_pd("R", &q), Err(DesignError::RNotPd { .. })));
        let bad = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]);
        assert!(matches!(
            check_psd("Q", &bad),
            Err(DesignError::QNotPsd { .. })
        ));
        let asym = DMatrix::from_row_slice(2, 2, &[1.0, 0.5, 0.0, 1.0]);
        assert!(matches!(
            check_psd("Q", &asym),
            Err(DesignError::NotSymmetric { .. })
        ));
    }

    #[test]
    fn lyapunov_solutions_satisfy_their_equations() {
        let a = DMatrix::from_row_slice(2, 2, &[-1.0, 2.0, 0.0, -3.0]);
        let w = DMatrix::identity(2, 2);
        let x = lyapunov_continuous(&a, &w).unwrap();
        assert!((a.transpose() * &x + &x * &a + &w).norm() < 1e-14);
        let f = &a * 0.2;
        let x = lyapunov_discrete(&f, &w).unwrap();
        assert!((f.transpose() * &x * &f - &x + &w).norm() < 1e-14);
    }
}
