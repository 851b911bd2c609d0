//! State estimation from the two measured positions (pure: samples in, estimates out).
//!
//! Two estimators share one interface: the steady-state Kalman filter of the design (the
//! default) and the finite differences the source documents used. Both see the command that
//! acts on the plant during the coming period, so an actuation delay of one sample (cyclic
//! synchronous mode) is modelled exactly: the loop passes the command that the drive will apply,
//! not the one it just computed.

use nalgebra::{DMatrix, DVector};

/// Which measured output is the derivative of which state (for finite differences).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layout {
    /// State index of each measured output (output i measures state `position[i]`).
    pub position: [usize; 2],
    /// State index of the rate of each measured output.
    pub rate: [usize; 2],
}

impl Layout {
    /// Document 000's cart: state [x, ẋ, φ, φ̇], outputs [x, φ].
    pub const CART: Layout = Layout {
        position: [0, 2],
        rate: [1, 3],
    };
    /// Document 001's rotary pendulum: state [θ, α, θ̇, α̇], outputs [θ, α].
    pub const ROTARY: Layout = Layout {
        position: [0, 1],
        rate: [2, 3],
    };
}

/// A steady-state Kalman filter in current-estimate form.
///
/// Predict with the discrete model, then correct with the innovation:
/// `x̄ = F·x̂ + G·u`, `x̂ = x̄ + M·(y − C·x̄)`.
#[derive(Debug, Clone)]
pub struct Kalman {
    f: DMatrix<f64>,
    g: DMatrix<f64>,
    c: DMatrix<f64>,
    m: DMatrix<f64>,
    estimate: DVector<f64>,
    started: bool,
    /// Workspace of `update`, so that a sample allocates nothing: x̄, C·x̄, y − C·x̄, M·(y − C·x̄).
    predicted: DVector<f64>,
    measured: DVector<f64>,
    innovation: DVector<f64>,
    correction: DVector<f64>,
}

impl Kalman {
    /// A filter from the discrete model (F, G, C) and the filter gain M (n × p).
    pub fn new(f: DMatrix<f64>, g: DMatrix<f64>, c: DMatrix<f64>, m: DMatrix<f64>) -> Self {
        let (n, p) = (f.nrows(), c.nrows());
        Kalman {
            f,
            g,
            c,
            m,
            estimate: DVector::zeros(n),
            started: false,
            predicted: DVector::zeros(n),
            measured: DVector::zeros(p),
            innovation: DVector::zeros(p),
            correction: DVector::zeros(n),
        }
    }

    /// Fold in the measurement `y` of this sample; `u_previous` is the command that acted on
    /// the plant since the previous sample.
    pub fn update(&mut self, y: &[f64], u_previous: f64) -> &DVector<f64> {
        if !self.started {
            // Start from the first measurement with zero rates: the pendulum is at rest.
            let y = DVector::from_column_slice(y);
            self.estimate = &self.c.transpose() * &y;
            self.started = true;
            return &self.estimate;
        }
        // x̄ = F·x̂ + G·u
        self.predicted.gemv(1.0, &self.f, &self.estimate, 0.0);
        for (x, g) in self.predicted.iter_mut().zip(self.g.iter()) {
            *x += g * u_previous;
        }
        // x̂ = x̄ + M·(y − C·x̄)
        self.measured.gemv(1.0, &self.c, &self.predicted, 0.0);
        for ((e, y), c) in self.innovation.iter_mut().zip(y).zip(self.measured.iter()) {
            *e = y - c;
        }
        self.correction.gemv(1.0, &self.m, &self.innovation, 0.0);
        for ((x, p), c) in self
            .estimate
            .iter_mut()
            .zip(self.predicted.iter())
            .zip(self.correction.iter())
        {
            *x = p + c;
        }
        &self.estimate
    }

    /// Continue from `estimate` (e.g. when another estimator handed over).
    pub fn set_estimate(&mut self, estimate: &DVector<f64>) {
        self.estimate = estimate.clone();
        self.started = true;
    }

    /// The current estimate.
    pub fn estimate(&self) -> &DVector<f64> {
        &self.estimate
    }
}

/// Finite differences of the measured positions (what documents 000 and 001 did).
#[derive(Debug, Clone)]
pub struct FiniteDifference {
    layout: Layout,
    sample_period_s: f64,
    previous: Option<[f64; 2]>,
    estimate: DVector<f64>,
}

impl FiniteDifference {
    /// An estimator for a plant of `states` states sampled every `sample_period_s`.
    pub fn new(layout: Layout, states: usize, sample_period_s: f64) -> Self {
        FiniteDifference {
            layout,
            sample_period_s,
            previous: None,
            estimate: DVector::zeros(states),
        }
    }

    /// Fold in the measurement `y` of this sample.
    pub fn update(&mut self, y: &[f64]) -> &DVector<f64> {
        let now = [y[0], y[1]];
        for i in 0..2 {
            self.estimate[self.layout.position[i]] = now[i];
            self.estimate[self.layout.rate[i]] = match self.previous {
                Some(before) => (now[i] - before[i]) / self.sample_period_s,
                None => 0.0,
            };
        }
        self.previous = Some(now);
        &self.estimate
    }

    /// The current estimate.
    pub fn estimate(&self) -> &DVector<f64> {
        &self.estimate
    }
}

/// The estimator the loop runs.
// One per run: the Kalman filter's workspace is worth more inline than the variants' sizes.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
pub enum Estimator {
    Kalman(Kalman),
    FiniteDifference(FiniteDifference),
}

impl Estimator {
    /// Fold in this sample's measurement; see [`Kalman::update`].
    pub fn update(&mut self, y: &[f64], u_previous: f64) -> &DVector<f64> {
        match self {
            Estimator::Kalman(k) => k.update(y, u_previous),
            Estimator::FiniteDifference(d) => d.update(y),
        }
    }
}

#[cfg(test)]
mod test {
    use super::*;

    #[test]
    fn finite_differences_follow_a_ramp() {
        let mut fd = FiniteDifference::new(Layout::CART, 4, 0.01);
        fd.update(&[0.0, 0.0]);
        let x = fd.update(&[0.001, -0.002]).clone();
        assert!((x[0] - 0.001).abs() < 1e-15);
        assert!((x[1] - 0.1).abs() < 1e-12);
        assert!((x[2] + 0.002).abs() < 1e-15);
        assert!((x[3] + 0.2).abs() < 1e-12);
    }

    #[test]
    fn kalman_with_unit_gain_tracks_the_measurement() {
        // M = Cᵀ makes the filter trust the measurement fully for the measured states.
        let f = DMatrix::identity(2, 2);
        let g = DMatrix::zeros(2, 1);
        let c = DMatrix::identity(2, 2);
        let m = DMatrix::identity(2, 2);
        let mut k = Kalman::new(f, g, c, m);
        k.update(&[1.0, 2.0], 0.0);
        let x = k.update(&[3.0, -1.0], 0.0);
        assert_eq!(x.as_slice(), &[3.0, -1.0]);
    }

    #[test]
    fn kalman_prediction_uses_the_applied_input() {
        // A pure integrator x⁺ = x + u with a zero gain: the estimate is the open-loop model.
        let f = DMatrix::identity(1, 1);
        let g = DMatrix::from_element(1, 1, 1.0);
        let c = DMatrix::from_row_slice(1, 1, &[1.0]);
        let m = DMatrix::zeros(1, 1);
        let mut k = Kalman::new(f, g, c, m);
        k.set_estimate(&DVector::zeros(1));
        k.update(&[0.0], 0.5);
        let x = k.update(&[0.0], 0.25);
        assert!((x[0] - 0.75).abs() < 1e-15);
    }
}
