//! Zero-order-hold discretisation and input delay by state augmentation.

use nalgebra::DMatrix;

use crate::error::{DesignError, Result};
use crate::linalg::{check_finite, check_shape, check_square, expm};
use crate::plant::Plant;

/// A discrete-time plant `x[k+1] = F x[k] + G u[k]`, `y[k] = C x[k] + D u[k]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Discrete {
    pub f: DMatrix<f64>,
    pub g: DMatrix<f64>,
    pub c: DMatrix<f64>,
    pub d: DMatrix<f64>,
    /// Sample time in s.
    pub ts: f64,
    /// Input delay built into the model, in s (0 for a plain ZOH model).
    pub input_delay_s: f64,
    /// Names of the (possibly augmented) states; stored inputs read `U[k-1]`, `U[k-2]`, ….
    pub state_names: Vec<String>,
    /// Names of the inputs.
    pub input_names: Vec<String>,
}

/// ZOH pair `(e^{A·t}, ∫₀ᵗ e^{A·s} ds · B)` from the exponential of `[[A, B], [0, 0]]·t`.
///
/// # Errors
/// `Dimension` for mismatched shapes, `NonFinite` for NaN/∞ input or an overflowing exponential.
pub fn zoh(a: &DMatrix<f64>, b: &DMatrix<f64>, t: f64) -> Result<(DMatrix<f64>, DMatrix<f64>)> {
    let n = check_square("A", a)?;
    check_shape("B", b, n, b.ncols())?;
    let m = b.ncols();
    let mut augmented = DMatrix::<f64>::zeros(n + m, n + m);
    augmented.view_mut((0, 0), (n, n)).copy_from(&(a * t));
    augmented.view_mut((0, n), (n, m)).copy_from(&(b * t));
    let e = expm(&augmented)?;
    Ok((
        e.view((0, 0), (n, n)).into_owned(),
        e.view((0, n), (n, m)).into_owned(),
    ))
}

fn check_ts(ts: f64) -> Result<()> {
    if ts.is_finite() && ts > 0.0 {
        Ok(())
    } else {
        Err(DesignError::SampleTime(ts))
    }
}

/// Discretise `plant` with a zero-order hold at sample time `ts` (s).
///
/// # Errors
/// `SampleTime` if `ts` is not a positive finite number; matrix errors as [`zoh`].
pub fn discretize(plant: &Plant, ts: f64) -> Result<Discrete> {
    check_ts(ts)?;
    let (f, g) = zoh(&plant.a, &plant.b, ts)?;
    Ok(Discrete {
        f,
        g,
        c: plant.c.clone(),
        d: plant.d.clone(),
        ts,
        input_delay_s: 0.0,
        state_names: plant.state_names.clone(),
        input_names: plant.input_names.clone(),
    })
}

/// Discretise `plant` at `ts` with an input delay of `delay_s` seconds (any non-negative value,
/// not only whole samples).
///
/// With `delay_s = d·ts + τ`, `0 < τ < ts`, the input `u[k−d−1]` acts for the first τ of each
/// sample and `u[k−d]` for the rest, so
/// `x[k+1] = Φx[k] + Γ₁u[k−d−1] + Γ₀u[k−d]` with `Γ₀ = ∫₀^{ts−τ}e^{As}ds·B` and
/// `Γ₁ = e^{A(ts−τ)}∫₀^τ e^{As}ds·B`. The model's state is `[x; u[k−d−1]; …; u[k−1]]`.
/// A delay within `1e-9·ts` of a whole number of samples is treated as whole.
///
/// # Errors
/// `SampleTime` for a bad `ts`, `Delay` for a negative or non-finite delay.
pub fn discretize_with_delay(plant: &Plant, ts: f64, delay_s: f64) -> Result<Discrete> {
    check_ts(ts)?;
    if !(delay_s.is_finite() && delay_s >= 0.0) {
        return Err(DesignError::Delay(delay_s));
    }
    let samples = delay_s / ts;
    let whole = samples.round();
    if (samples - whole).abs() <= 1e-9 {
        let mut model = discretize(plant, ts)?.with_input_delay(whole as usize);
        model.input_delay_s = delay_s;
        return Ok(model);
    }
    let d = samples.floor() as usize;
    let tau = delay_s - d as f64 * ts;
    let (phi_late, gamma_late) = zoh(&plant.a, &plant.b, ts - tau)?;
    let (_, gamma_early) = zoh(&plant.a, &plant.b, tau)?;
    let (phi, _) = zoh(&plant.a, &plant.b, ts)?;
    let gamma_0 = gamma_late;
    let gamma_1 = &phi_late * gamma_early;

    let n = plant.n_states();
    let m = plant.n_inputs();
    let stored = d + 1;
    let size = n + stored * m;
    let mut f = DMatrix::<f64>::zeros(size, size);
    let mut g = DMatrix::<f64>::zeros(size, m);
    f.view_mut((0, 0), (n, n)).copy_from(&phi);
    // Block j (0-based) holds u[k − d − 1 + j]; the oldest acts first in the sample.
    f.view_mut((0, n), (n, m)).copy_from(&gamma_1);
    if d >= 1 {
        f.view_mut((0, n + m), (n, m)).copy_from(&gamma_0);
    } else {
        g.view_mut((0, 0), (n, m)).copy_from(&gamma_0);
    }
    shift_register(&mut f, &mut g, n, m, stored);
    let (c, dd) = delayed_output(&plant.c, &plant.d, size);
    check_finite("F", &f)?;
    Ok(Discrete {
        f,
        g,
        c,
        d: dd,
        ts,
        input_delay_s: delay_s,
        state_names: augmented_names(&plant.state_names, &plant.input_names, stored),
        input_names: plant.input_names.clone(),
    })
}

/// Fill the shift register of stored inputs: block j ← block j+1, the last block ← u[k].
fn shift_register(f: &mut DMatrix<f64>, g: &mut DMatrix<f64>, n: usize, m: usize, stored: usize) {
    for j in 0..stored {
        let row = n + j * m;
        if j + 1 < stored {
            f.view_mut((row, n + (j + 1) * m), (m, m))
                .copy_from(&DMatrix::identity(m, m));
        } else {
            g.view_mut((row, 0), (m, m))
                .copy_from(&DMatrix::identity(m, m));
        }
    }
}

/// Output of a delayed model: the feedthrough reads the oldest stored input.
fn delayed_output(c: &DMatrix<f64>, d: &DMatrix<f64>, size: usize) -> (DMatrix<f64>, DMatrix<f64>) {
    let n = c.ncols();
    let mut c_aug = DMatrix::<f64>::zeros(c.nrows(), size);
    c_aug.view_mut((0, 0), (c.nrows(), n)).copy_from(c);
    c_aug.view_mut((0, n), (d.nrows(), d.ncols())).copy_from(d);
    (c_aug, DMatrix::zeros(d.nrows(), d.ncols()))
}

fn augmented_names(states: &[String], inputs: &[String], stored: usize) -> Vec<String> {
    let mut names = states.to_vec();
    for j in 0..stored {
        let age = stored - j;
        for input in inputs {
            names.push(format!("{input}[k-{age}]"));
        }
    }
    names
}

impl Discrete {
    /// Number of states (including stored inputs).
    pub fn n_states(&self) -> usize {
        self.f.nrows()
    }

    /// This model with `steps` whole samples of input delay, by augmenting the state with the
    /// previous inputs: `z = [x; u[k−steps]; …; u[k−1]]`,
    /// `F' = [[F, G, 0…]; [0, 0, I, …]; …; [0 … 0]]`, `G' = [0; …; 0; I]`.
    ///
    /// Drives in cyclic synchronous mode apply a command at the next SYNC: `steps = 1`.
    /// The augmented F is singular (its shift register has only zero eigenvalues), which the
    /// doubling DARE solver handles.
    #[must_use]
    pub fn with_input_delay(&self, steps: usize) -> Discrete {
        if steps == 0 {
            return self.clone();
        }
        let n = self.n_states();
        let m = self.g.ncols();
        let size = n + steps * m;
        let mut f = DMatrix::<f64>::zeros(size, size);
        let mut g = DMatrix::<f64>::zeros(size, m);
        f.view_mut((0, 0), (n, n)).copy_from(&self.f);
        f.view_mut((0, n), (n, m)).copy_from(&self.g);
        shift_register(&mut f, &mut g, n, m, steps);
        let (c, d) = delayed_output(&self.c, &self.d, size);
        Discrete {
            f,
            g,
            c,
            d,
            ts: self.ts,
            input_delay_s: self.input_delay_s + steps as f64 * self.ts,
            state_names: augmented_names(&self.state_names, &self.input_names, steps),
            input_names: self.input_names.clone(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn first_order() -> Plant {
        // ẋ = −x + u: F = e^{−ts}, G = 1 − e^{−ts}.
        Plant::new(
            "lag",
            DMatrix::from_element(1, 1, -1.0),
            DMatrix::from_element(1, 1, 1.0),
            DMatrix::from_element(1, 1, 1.0),
            None,
        )
        .unwrap()
    }

    #[test]
    fn zoh_of_first_order_lag() {
        let d = discretize(&first_order(), 0.1).unwrap();
        assert!((d.f[(0, 0)] - (-0.1_f64).exp()).abs() < 1e-15);
        assert!((d.g[(0, 0)] - (1.0 - (-0.1_f64).exp())).abs() < 1e-15);
    }

    #[test]
    fn bad_sample_times_are_errors() {
        for ts in [0.0, -0.01, f64::NAN, f64::INFINITY] {
            let e = discretize(&first_order(), ts).unwrap_err();
            assert!(matches!(e, DesignError::SampleTime(_)));
        }
        assert_eq!(
            discretize(&first_order(), 0.0).unwrap_err().to_string(),
            "sample time 0 s: sample time must be > 0 s"
        );
        let e = discretize_with_delay(&first_order(), 0.1, -1.0).unwrap_err();
        assert!(matches!(e, DesignError::Delay(_)));
    }

    #[test]
    fn whole_sample_delay_shifts_the_input() {
        let d = discretize(&first_order(), 0.1).unwrap().with_input_delay(2);
        assert_eq!(d.n_states(), 3);
        assert_eq!(d.state_names, vec!["x1", "u1[k-2]", "u1[k-1]"]);
        // Impulse u[0] = 1 reaches x at k = 3 (two samples late).
        let mut z = DMatrix::<f64>::zeros(3, 1);
        let mut trace = Vec::new();
        for k in 0..4 {
            let u = if k == 0 { 1.0 } else { 0.0 };
            z = &d.f * &z + &d.g * u;
            trace.push(z[(0, 0)]);
        }
        assert_eq!(trace[0], 0.0);
        assert_eq!(trace[1], 0.0);
        assert!((trace[2] - (1.0 - (-0.1_f64).exp())).abs() < 1e-15);
    }

    #[test]
    fn fractional_delay_splits_the_sample() {
        // ẋ = u (integrator): over one sample, Γ₀ = ts − τ, Γ₁ = τ.
        let plant = Plant::new(
            "integrator",
            DMatrix::zeros(1, 1),
            DMatrix::from_element(1, 1, 1.0),
            DMatrix::from_element(1, 1, 1.0),
            None,
        )
        .unwrap();
        let d = discretize_with_delay(&plant, 0.01, 0.013).unwrap();
        // d = 1 whole sample, τ = 3 ms: state [x, u[k-2], u[k-1]].
        assert_eq!(d.n_states(), 3);
        assert!((d.f[(0, 1)] - 0.003).abs() < 1e-15);
        assert!((d.f[(0, 2)] - 0.007).abs() < 1e-15);
        assert_eq!(d.g[(2, 0)], 1.0);
        // Below one sample: [x, u[k-1]], current input acts for ts − τ.
        let d = discretize_with_delay(&plant, 0.01, 0.004).unwrap();
        assert_eq!(d.n_states(), 2);
        assert!((d.f[(0, 1)] - 0.004).abs() < 1e-15);
        assert!((d.g[(0, 0)] - 0.006).abs() < 1e-15);
        // A whole number of samples is the plain shift register.
        let whole = discretize_with_delay(&plant, 0.01, 0.02).unwrap();
        assert_eq!(
            whole.f,
            discretize(&plant, 0.01).unwrap().with_input_delay(2).f
        );
    }
}
