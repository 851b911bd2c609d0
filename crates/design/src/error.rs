//! The one error type of the crate: every failure names the offending quantity.

/// A design step that cannot produce a meaningful answer.
///
/// Every message names the problem and the value that caused it, so a CLI can print it as its
/// one-line reason.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DesignError {
    /// A matrix has the wrong shape for its role.
    #[error("{what} must be {expected_rows}×{expected_cols}, got {rows}×{cols}")]
    Dimension {
        what: String,
        expected_rows: usize,
        expected_cols: usize,
        rows: usize,
        cols: usize,
    },
    /// A model has no states or no inputs.
    #[error("{what} must not be empty")]
    Empty { what: String },
    /// A matrix holds NaN or an infinity.
    #[error("{what} has a non-finite entry {value} at row {row}, column {col}")]
    NonFinite {
        what: String,
        row: usize,
        col: usize,
        value: f64,
    },
    /// A weight or covariance that must be symmetric is not.
    #[error("{what} is not symmetric (largest |{what} - {what}ᵀ| entry is {})", fmt_real(*asymmetry))]
    NotSymmetric { what: String, asymmetry: f64 },
    /// A state weight (or process noise covariance) is not positive semidefinite.
    #[error("{what} is not positive semidefinite (smallest eigenvalue {})", fmt_real(*min_eigenvalue))]
    QNotPsd { what: String, min_eigenvalue: f64 },
    /// An input weight (or measurement noise covariance) is not positive definite.
    #[error("{what} is not positive definite (smallest eigenvalue {})", fmt_real(*min_eigenvalue))]
    RNotPd { what: String, min_eigenvalue: f64 },
    /// A mode that needs stabilising cannot be moved by the input.
    #[error(
        "the pair (A, B) is not stabilisable: the mode λ = {} is not {} and not controllable from the input",
        fmt_complex(*re, *im), if *discrete { "inside the unit circle" } else { "in the open left half-plane" }
    )]
    Unstabilisable { re: f64, im: f64, discrete: bool },
    /// An unstable mode is invisible in the measurements (Kalman design).
    #[error(
        "the pair (A, {through}) is not detectable: the mode λ = {} is not {} and not seen by {through}",
        fmt_complex(*re, *im), if *discrete { "inside the unit circle" } else { "in the open left half-plane" }
    )]
    Undetectable {
        re: f64,
        im: f64,
        discrete: bool,
        through: String,
    },
    /// A mode on the stability boundary is invisible to a weight, so no stabilising solution
    /// exists (LQR: unweighted by Q; Kalman: not excited by the process noise).
    #[error(
        "the mode λ = {} lies on the {} and is {}: no stabilising Riccati solution exists",
        fmt_complex(*re, *im), if *discrete { "unit circle" } else { "imaginary axis" }, invisible
    )]
    BoundaryMode {
        re: f64,
        im: f64,
        discrete: bool,
        /// What the mode is invisible to, e.g. "not weighted by Q".
        invisible: String,
    },
    /// The sample time is zero, negative or not finite.
    #[error("sample time {0} s: sample time must be > 0 s")]
    SampleTime(f64),
    /// The input delay is negative or not finite.
    #[error("input delay {0} s: delay must be >= 0 s")]
    Delay(f64),
    /// A physical model parameter is out of its range.
    #[error("parameter {name} = {value}: {expected}")]
    Parameter {
        name: String,
        value: f64,
        expected: String,
    },
    /// An iterative solver stopped without meeting its tolerance.
    #[error("{solver} did not converge in {iterations} iterations (last relative change {})", fmt_real(*last_change))]
    NoConvergence {
        solver: String,
        iterations: usize,
        last_change: f64,
    },
    /// A solver produced a solution that does not stabilise the closed loop.
    #[error("{solver}: the solution does not stabilise the closed loop (eigenvalue {})", fmt_complex(*re, *im))]
    NotStabilising { solver: String, re: f64, im: f64 },
    /// A matrix that must be inverted is numerically singular.
    #[error("{what} is singular")]
    Singular { what: String },
    /// A computation left the floating-point range (entries near 1e300 and beyond).
    #[error("{what} overflowed the floating-point range; rescale the model's units")]
    Overflow { what: String },
    /// A plant description (TOML) could not be read.
    #[error("plant description: {0}")]
    Description(String),
}

/// Write a real number for a message: up to six decimals, scientific when tiny or huge.
pub(crate) fn fmt_real(x: f64) -> String {
    if x == 0.0 || !x.is_finite() {
        return format!("{x}");
    }
    if (1e-4..1e6).contains(&x.abs()) {
        let text = format!("{x:.6}");
        text.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        format!("{x:.3e}")
    }
}

/// Write a complex number for a message; parts below `1e-12·max(1, |λ|)` (rounding noise) as 0.
pub(crate) fn fmt_complex(re: f64, im: f64) -> String {
    let scale = re.hypot(im).max(1.0);
    let part = |x: f64| {
        if x.abs() <= 1e-12 * scale {
            "0".to_string()
        } else {
            fmt_real(x)
        }
    };
    let (re_text, im_text) = (part(re), part(im.abs()));
    if im_text == "0" {
        re_text
    } else if im > 0.0 {
        format!("{re_text} + {im_text}i")
    } else {
        format!("{re_text} - {im_text}i")
    }
}

/// Result with the crate's error.
pub type Result<T, E = DesignError> = std::result::Result<T, E>;

#[cfg(test)]
mod tests {
    use super::{fmt_complex, fmt_real};

    #[test]
    fn complex_numbers_in_messages() {
        assert_eq!(fmt_complex(7.2e-17, 0.0), "0");
        assert_eq!(fmt_complex(-5.36042, 1.4264), "-5.36042 + 1.4264i");
        assert_eq!(fmt_complex(2.0, -0.5), "2 - 0.5i");
        assert_eq!(fmt_real(-1.0), "-1");
        assert_eq!(fmt_real(-2.5e-9), "-2.500e-9");
    }
}
