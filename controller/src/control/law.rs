//! The control law: state feedback with optional integral action and saturation (pure).
//!
//! `u = −k_x·(x̂ − x_ref) − k_d·u_prev − k_i·z`, where `u_prev` is the command still in flight
//! (present when the design accounts for one sample of actuation delay) and `z` the integral of
//! the position error (LQI). The integral is frozen while the command saturates (anti-windup by
//! conditional integration), and the command is clamped to ±U_max before it leaves.

use nalgebra::DVector;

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

/// What the law produced this cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LawOutput {
    /// The command after saturation.
    pub u: f64,
    /// The command before saturation.
    pub unsaturated: f64,
    /// The command hit ±U_max.
    pub saturated: bool,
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
        }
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
        let u = unsaturated.clamp(-self.u_max, self.u_max);
        let saturated = u != unsaturated;
        if self.gains.integral.is_some() && !saturated {
            self.integral += error[self.position_index] * self.sample_period_s;
        }
        self.in_flight = u;
        LawOutput {
            u,
            unsaturated,
            saturated,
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
    }

    /// The integral of the position error.
    pub fn integral(&self) -> f64 {
        self.integral
    }
}

#[cfg(test)]
mod test {
    use super::*;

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
