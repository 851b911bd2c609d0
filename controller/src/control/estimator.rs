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
/// `x̄ = F·x̂ + G·u`, `x̂ = x̄ + M·(y − C·x̄)`. The filter's state may extend the plant's with
/// states the law never sees (a measurement bias, see [`Kalman::with_output_bias`]): the
/// estimate it publishes is the plant's states, the first ones of its own.
#[derive(Debug, Clone)]
pub struct Kalman {
    f: DMatrix<f64>,
    g: DMatrix<f64>,
    c: DMatrix<f64>,
    m: DMatrix<f64>,
    /// The filter's own state: the plant's states, then any bias states.
    state: DVector<f64>,
    /// The plant's states of `state`: what the filter publishes.
    estimate: DVector<f64>,
    started: bool,
    /// Workspace of `update`, so that a sample allocates nothing: x̄, C·x̄, y − C·x̄, M·(y − C·x̄).
    predicted: DVector<f64>,
    measured: DVector<f64>,
    innovation: DVector<f64>,
    correction: DVector<f64>,
    /// The prediction with the plant's nonlinear model instead of (F, G), if set.
    nonlinear: Option<NonlinearPrediction>,
}

/// A plant's nonlinear model, integrated over one sample for the filter's prediction
/// ([`Kalman::with_nonlinear_prediction`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NonlinearPrediction {
    model: PlantModel,
    steps: usize,
    step_s: f64,
}

/// The parameters of the plant the controller models.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PlantModel {
    /// Document 000's cart.
    Cart(plant::CartParams),
    /// Document 001's rotary pendulum.
    Rotary(plant::RotaryParams),
}

impl PlantModel {
    /// The model without its limits: no saturation of the command, the servo or the motor
    /// voltage, no end stops, no static friction (what a law linearising it needs: at a limit
    /// the input would have no effect, and the law's own constraints keep the plant off it).
    pub fn smooth(self) -> PlantModel {
        match self {
            PlantModel::Cart(p) => PlantModel::Cart(plant::CartParams {
                rail_limit_m: f64::INFINITY,
                command_limit: f64::INFINITY,
                velocity_limit_m_s: f64::INFINITY,
                acceleration_limit_m_s2: f64::INFINITY,
                ..p
            }),
            PlantModel::Rotary(p) => PlantModel::Rotary(plant::RotaryParams {
                voltage_limit_v: f64::INFINITY,
                breakaway_voltage_v: 0.0,
                arm_limit_rad: f64::INFINITY,
                ..p
            }),
        }
    }
}

impl NonlinearPrediction {
    /// `model` integrated over `sample_period_s` in equal RK4 steps of at most 1 ms.
    pub fn new(model: PlantModel, sample_period_s: f64) -> Self {
        let steps = (sample_period_s / 1e-3).ceil().clamp(1.0, 1000.0) as usize;
        NonlinearPrediction {
            model,
            steps,
            step_s: sample_period_s / steps as f64,
        }
    }

    /// The plant state one sample after `x` with the command `u` held (the model's end
    /// stops, saturation and friction included).
    pub fn predict(&self, x: &plant::State, u: f64) -> plant::State {
        let mut plant = match self.model {
            PlantModel::Cart(p) => plant::Plant::Cart(plant::CartPlant::new(p, *x)),
            PlantModel::Rotary(p) => plant::Plant::Rotary(plant::RotaryPlant::new(p, *x)),
        };
        for _ in 0..self.steps {
            plant.step(u, self.step_s);
        }
        plant.state()
    }
}

/// A constant bias on one measured output, estimated by the Kalman filter as a random walk.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bias {
    /// The output's change per unit of the bias state (e.g. one encoder count, so that the
    /// state is in counts and its variance well scaled).
    pub unit: f64,
    /// Variance of the bias's change per sample, in its units².
    pub variance_per_sample: f64,
}

impl Kalman {
    /// A filter from the discrete model (F, G, C) and the filter gain M (n × p).
    pub fn new(f: DMatrix<f64>, g: DMatrix<f64>, c: DMatrix<f64>, m: DMatrix<f64>) -> Self {
        let n = f.nrows();
        Self::over(f, g, c, m, n)
    }

    /// A filter whose first `plant_states` states are the plant's (the rest are not published).
    fn over(
        f: DMatrix<f64>,
        g: DMatrix<f64>,
        c: DMatrix<f64>,
        m: DMatrix<f64>,
        plant_states: usize,
    ) -> Self {
        let (n, p) = (f.nrows(), c.nrows());
        Kalman {
            f,
            g,
            c,
            m,
            state: DVector::zeros(n),
            estimate: DVector::zeros(plant_states),
            started: false,
            predicted: DVector::zeros(n),
            measured: DVector::zeros(p),
            innovation: DVector::zeros(p),
            correction: DVector::zeros(n),
            nonlinear: None,
        }
    }

    /// The steady-state filter of the discrete plant (F, G, C) with process noise covariance
    /// `qn` (n × n) and measurement noise covariance `rn` (p × p), and a constant bias state
    /// on every output that `biases` (one entry per output) gives one.
    ///
    /// A bias explains what the plant cannot: an encoder that reads a constant tilt of an
    /// unstable pendulum (the true one must average upright, or the arm would accelerate away)
    /// is read as offset, not as a tilt the law must hold the arm off its reference against.
    ///
    /// # Errors
    /// The design's (an undetectable unstable mode, covariances not positive), and not one
    /// entry of `biases` per output.
    pub fn design(
        f: &DMatrix<f64>,
        g: &DMatrix<f64>,
        c: &DMatrix<f64>,
        qn: &DMatrix<f64>,
        rn: &DMatrix<f64>,
        biases: &[Option<Bias>],
    ) -> Result<Self, design::DesignError> {
        let (n, p) = (f.nrows(), c.nrows());
        if biases.len() != p {
            return Err(design::DesignError::Dimension {
                what: "output biases".to_string(),
                expected_rows: p,
                expected_cols: 1,
                rows: biases.len(),
                cols: 1,
            });
        }
        let biased: Vec<(usize, Bias)> = biases
            .iter()
            .enumerate()
            .filter_map(|(i, b)| b.map(|b| (i, b)))
            .collect();
        let size = n + biased.len();
        let mut fa = DMatrix::identity(size, size);
        fa.view_mut((0, 0), (n, n)).copy_from(f);
        let mut ga = DMatrix::zeros(size, g.ncols());
        ga.view_mut((0, 0), (n, g.ncols())).copy_from(g);
        let mut ca = DMatrix::zeros(p, size);
        ca.view_mut((0, 0), (p, n)).copy_from(c);
        let mut qa = DMatrix::zeros(size, size);
        qa.view_mut((0, 0), (n, n)).copy_from(qn);
        for (i, &(output, bias)) in biased.iter().enumerate() {
            ca[(output, n + i)] = bias.unit;
            qa[(n + i, n + i)] = bias.variance_per_sample;
        }
        let k = design::kalman_discrete(&fa, None, &ca, &qa, rn)?;
        Ok(Self::over(fa, ga, ca, k.m, n))
    }

    /// Fold in the measurement `y` of this sample; `u_previous` is the command that acted on
    /// the plant since the previous sample.
    pub fn update(&mut self, y: &[f64], u_previous: f64) -> &DVector<f64> {
        let n = self.estimate.len();
        if !self.started {
            // Start from the first measurement with zero rates and no bias: at rest.
            let y = DVector::from_column_slice(y);
            self.state = self.c.transpose() * &y;
            self.state.rows_mut(n, self.state.len() - n).fill(0.0);
            self.started = true;
            self.estimate.copy_from(&self.state.rows(0, n));
            return &self.estimate;
        }
        // x̄ = F·x̂ + G·u
        self.predicted.gemv(1.0, &self.f, &self.state, 0.0);
        for (x, g) in self.predicted.iter_mut().zip(self.g.iter()) {
            *x += g * u_previous;
        }
        if let Some(nonlinear) = &self.nonlinear {
            // The plant's states by its nonlinear model; the bias states as F has them.
            let mut x = [0.0; plant::STATE_DIM];
            x.copy_from_slice(&self.state.as_slice()[..plant::STATE_DIM]);
            let next = nonlinear.predict(&x, u_previous);
            self.predicted.as_mut_slice()[..plant::STATE_DIM].copy_from_slice(&next);
        }
        // x̂ = x̄ + M·(y − C·x̄)
        self.measured.gemv(1.0, &self.c, &self.predicted, 0.0);
        for ((e, y), c) in self.innovation.iter_mut().zip(y).zip(self.measured.iter()) {
            *e = y - c;
        }
        self.correction.gemv(1.0, &self.m, &self.innovation, 0.0);
        for ((x, p), c) in self
            .state
            .iter_mut()
            .zip(self.predicted.iter())
            .zip(self.correction.iter())
        {
            *x = p + c;
        }
        self.estimate.copy_from(&self.state.rows(0, n));
        &self.estimate
    }

    /// This filter predicting with `nonlinear` instead of its linear model; the gain stays.
    ///
    /// The linear prediction is the model linearised upright: 30° off, sin φ is 4.5 % below
    /// φ and the cart's pull on the pendulum (cos φ) 13 % below its upright value, and the
    /// filter's estimate of a falling pendulum lags the fall. `None` for a filter whose plant
    /// has not the four states of the plants' models.
    #[must_use]
    pub fn with_nonlinear_prediction(mut self, nonlinear: NonlinearPrediction) -> Option<Self> {
        if self.estimate.len() != plant::STATE_DIM {
            return None;
        }
        self.nonlinear = Some(nonlinear);
        Some(self)
    }

    /// Continue from the plant state `estimate` (e.g. when another estimator handed over);
    /// the bias states keep their values.
    pub fn set_estimate(&mut self, estimate: &DVector<f64>) {
        let n = self.estimate.len();
        self.state.rows_mut(0, n).copy_from(estimate);
        self.estimate.copy_from(estimate);
        self.started = true;
    }

    /// The current estimate of the plant's states.
    pub fn estimate(&self) -> &DVector<f64> {
        &self.estimate
    }

    /// The current estimate of the bias states, in their units (empty without any).
    pub fn biases(&self) -> &[f64] {
        &self.state.as_slice()[self.estimate.len()..]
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

    /// A cart pendulum let go at 30° with the cart held (command 0), measured exactly every
    /// 10 ms from the rig's own simulator (the emulated drive's physics): the filter that
    /// predicts with the nonlinear model follows the fall, the linear one lags it.
    #[test]
    fn the_nonlinear_prediction_follows_a_pendulum_falling_from_30_degrees() {
        let worst_rate_error = |nonlinear: bool| -> f64 {
            let mut config = rig::Config::default();
            config.controller.nonlinear_prediction = nonlinear;
            config.scenario.initial_angle_deg = 30.0;
            let plan = crate::plan::plan(&config).unwrap();
            let Estimator::Kalman(mut filter) = plan.estimator else {
                panic!("the default estimator is the Kalman filter");
            };
            let mut truth = config.simulator();
            truth.release();
            let state = |sim: &plant::Simulator| sim.plant().state();
            filter.set_estimate(&DVector::from_column_slice(&state(&truth)));
            let mut worst: f64 = 0.0;
            for k in 1..=15 {
                truth.advance_to(f64::from(k) * 0.01, 0.0);
                let x = state(&truth);
                let estimate = filter.update(&[x[0], x[2]], 0.0);
                worst = worst.max((estimate[3] - x[3]).abs());
            }
            let x = state(&truth);
            assert!(
                x[2] > 45f64.to_radians(),
                "it fell: {:.1}°",
                x[2].to_degrees()
            );
            worst
        };
        let (linear, nonlinear) = (worst_rate_error(false), worst_rate_error(true));
        assert!(
            nonlinear < 0.2 * linear,
            "angular rate off by {nonlinear:.4} rad/s (nonlinear) against {linear:.4} rad/s"
        );
    }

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
    fn a_constant_reading_the_model_cannot_hold_is_taken_as_bias() {
        // x⁺ = 0.5·x decays: a reading that stays at 1 can only be an offset of the sensor.
        let f = DMatrix::from_element(1, 1, 0.5);
        let g = DMatrix::zeros(1, 1);
        let c = DMatrix::from_element(1, 1, 1.0);
        let q = DMatrix::from_element(1, 1, 1e-4);
        let r = DMatrix::from_element(1, 1, 1e-2);
        let bias = Bias {
            unit: 0.5,
            variance_per_sample: 1e-3,
        };
        let mut k = Kalman::design(&f, &g, &c, &q, &r, &[Some(bias)]).unwrap();
        for _ in 0..2000 {
            k.update(&[1.0], 0.0);
        }
        assert_eq!(k.estimate().len(), 1);
        assert!(k.estimate()[0].abs() < 1e-9, "{}", k.estimate()[0]);
        // In units of 0.5: a bias of 2 units reads as 1.
        assert!((k.biases()[0] - 2.0).abs() < 1e-9, "{:?}", k.biases());
        let mut plain = Kalman::design(&f, &g, &c, &q, &r, &[None]).unwrap();
        for _ in 0..2000 {
            plain.update(&[1.0], 0.0);
        }
        // Without one the filter settles where prediction and correction balance, off zero.
        assert!(plain.biases().is_empty());
        assert!(plain.estimate()[0] > 0.01, "{}", plain.estimate()[0]);
    }

    #[test]
    fn a_bias_per_output_or_none() {
        let one = DMatrix::from_element(1, 1, 1.0);
        let err = Kalman::design(&one, &one, &one, &one, &one, &[]).unwrap_err();
        assert!(
            err.to_string()
                .starts_with("output biases must be 1×1, got 0×1"),
            "{err}"
        );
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
