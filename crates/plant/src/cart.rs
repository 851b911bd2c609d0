//! Document 000's plant: a pendulum on a cart that a velocity servo moves.
//!
//! The servo runs its own velocity loop and is strong enough that the pendulum does not load
//! it (the document's assumption), so the coupling is one-way:
//!
//! ```text
//! servo      T·ẍ + ẋ = K·(u + bias)           u = command in volt-equivalent, saturated
//! pendulum   l_e·φ̈ + ẍ·cos φ = g·sin φ − l_e·c·φ̇
//! ```
//!
//! `φ` is measured from the upright vertical, positive in the sense in which a positive cart
//! acceleration tips the pendulum back (document 000's `A[3][1]` = 1/(l·T), `B[3]` = −K/(l·T)).
//! `l_e` is `l` for the point mass of the document; for a uniform rod whose centre of mass is
//! at `l` (length 2·l, inertia 4/3·m·l² about the pivot) it is 4/3·l. `c` is viscous pivot
//! friction in 1/s. The servo's command, velocity reference and acceleration are each clipped
//! at their limits, the way a real drive clips them.
//!
//! The rail has limit switches at ±`rail_limit_m` (reported, so the drive can fault) and hard
//! end stops a little further out, where the cart stops dead and the pendulum takes the
//! impulse.

use serde::{Deserialize, Serialize};

use super::{STATE_DIM, State, StepReport, rk4_step};

/// Distance from the limit switch to the mechanical end stop, in m.
pub const END_STOP_MARGIN_M: f64 = 0.05;

/// How the pendulum's mass is distributed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PendulumModel {
    /// All mass at distance l from the pivot (document 000, eq. 4).
    #[default]
    PointMass,
    /// A uniform rigid rod of length 2·l (centre of mass at l), with its own inertia.
    Rod,
}

/// Document 000's cart pendulum, in SI units: the `[plant.cart]` table of the configuration.
///
/// The same type describes the controller's nominal model and the emulated truth; every field
/// has document 000's value by default.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CartParams {
    /// Pivot to centre of mass, in m (l).
    pub length_m: f64,
    /// Velocity servo time constant T, in s.
    pub servo_time_constant_s: f64,
    /// Velocity servo gain K, in (m/s) per volt-equivalent of command.
    pub servo_gain: f64,
    /// Gravity g, in m/s².
    pub gravity_m_s2: f64,
    /// Pendulum mass, in kg (only the rod model and the reaction-free servo use it).
    pub pendulum_mass_kg: f64,
    /// Mass distribution of the pendulum.
    pub pendulum_model: PendulumModel,
    /// Viscous pivot friction, in 1/s (φ̈ gets −c·φ̇); 0 = frictionless.
    pub pivot_friction_per_s: f64,
    /// Rail travel limit, in m (±): limit switches where the drive faults with EMCY 0xFF00.
    pub rail_limit_m: f64,
    /// Command saturation, in volt-equivalent (±).
    pub command_limit: f64,
    /// Servo velocity saturation, in m/s (±).
    pub velocity_limit_m_s: f64,
    /// Servo acceleration saturation, in m/s² (±).
    pub acceleration_limit_m_s2: f64,
}

impl Default for CartParams {
    /// Document 000's plant: l = 0.225 m, T = 10 ms, K = 1, g = 9.81, ±10 V, point mass.
    fn default() -> Self {
        CartParams {
            length_m: 0.225,
            servo_time_constant_s: 0.01,
            servo_gain: 1.0,
            gravity_m_s2: 9.81,
            pendulum_mass_kg: 0.26,
            pendulum_model: PendulumModel::PointMass,
            pivot_friction_per_s: 0.0,
            rail_limit_m: 0.5,
            command_limit: 10.0,
            velocity_limit_m_s: 3.0,
            acceleration_limit_m_s2: 60.0,
        }
    }
}

impl CartParams {
    /// Document 000's plant (the default).
    pub fn document_000() -> CartParams {
        CartParams::default()
    }

    /// The mechanical end stops at ± this position, in m: a margin beyond the limit switches.
    pub fn end_stop_m(&self) -> f64 {
        self.rail_limit_m + END_STOP_MARGIN_M
    }

    /// The equivalent pendulum length l_e (l for a point mass, 4/3·l for the rod), in m.
    pub fn equivalent_length_m(&self) -> f64 {
        match self.pendulum_model {
            PendulumModel::PointMass => self.length_m,
            PendulumModel::Rod => 4.0 / 3.0 * self.length_m,
        }
    }

    /// The cart's acceleration at position `x`, velocity `v` under command `u`, with
    /// `command_bias` (volt-equivalent) added to the saturated command before the servo.
    pub fn cart_acceleration(&self, x: f64, v: f64, u: f64, command_bias: f64) -> f64 {
        let u = if u.is_finite() { u } else { 0.0 };
        let command = u.clamp(-self.command_limit, self.command_limit);
        let reference = (self.servo_gain * (command + command_bias))
            .clamp(-self.velocity_limit_m_s, self.velocity_limit_m_s);
        let accel = ((reference - v) / self.servo_time_constant_s)
            .clamp(-self.acceleration_limit_m_s2, self.acceleration_limit_m_s2);
        let end_stop = self.end_stop_m();
        let pressed_right = x >= end_stop && v >= 0.0 && accel > 0.0;
        let pressed_left = x <= -end_stop && v <= 0.0 && accel < 0.0;
        if pressed_right || pressed_left {
            0.0
        } else {
            accel
        }
    }

    /// The state derivative `ẋ = f(x, u)` of a servo without command offset.
    pub fn derivative(&self, s: &State, u: f64) -> State {
        self.derivative_with_bias(s, u, 0.0)
    }

    /// The state derivative with `command_bias` (volt-equivalent) added to the command.
    pub fn derivative_with_bias(&self, s: &State, u: f64, command_bias: f64) -> State {
        let [x, v, phi, omega] = *s;
        let accel = self.cart_acceleration(x, v, u, command_bias);
        let (sin, cos) = phi.sin_cos();
        let alpha = (self.gravity_m_s2 * sin - accel * cos) / self.equivalent_length_m()
            - self.pivot_friction_per_s * omega;
        [v, accel, omega, alpha]
    }

    /// The analytic linearisation at upright and rest, saturations inactive: `(A, B)`.
    pub fn linearised(&self) -> ([[f64; STATE_DIM]; STATE_DIM], [f64; STATE_DIM]) {
        let t = self.servo_time_constant_s;
        let l = self.equivalent_length_m();
        let k = self.servo_gain;
        (
            [
                [0.0, 1.0, 0.0, 0.0],
                [0.0, -1.0 / t, 0.0, 0.0],
                [0.0, 0.0, 0.0, 1.0],
                [
                    0.0,
                    1.0 / (l * t),
                    self.gravity_m_s2 / l,
                    -self.pivot_friction_per_s,
                ],
            ],
            [0.0, k / t, 0.0, -k / (l * t)],
        )
    }

    /// The pendulum's mechanical energy per unit mass, in J/kg, zero hanging at rest.
    ///
    /// Conserved when the cart does not accelerate (at rest or at constant velocity) and the
    /// pivot is frictionless: then the pendulum is a conservative one-degree-of-freedom system
    /// with `E = ½·(J/m)·φ̇² + g·l·(1 + cos φ)`, `J/m = l·l_e`.
    pub fn pendulum_energy_per_kg(&self, s: &State) -> f64 {
        let inertia_per_kg = self.length_m * self.equivalent_length_m();
        0.5 * inertia_per_kg * s[3] * s[3] + self.gravity_m_s2 * self.length_m * (1.0 + s[2].cos())
    }
}

/// The cart plant with its state `[x, ẋ, φ, φ̇]`.
///
/// Besides its parameters the servo may have a constant offset on its command: a drive whose
/// velocity demand is off by a bias (document 000's offset) follows `K·(u + bias)`.
#[derive(Debug, Clone, PartialEq)]
pub struct CartPlant {
    params: CartParams,
    command_bias: f64,
    state: State,
}

impl CartPlant {
    /// A plant at `state`, its servo without command offset.
    pub fn new(params: CartParams, state: State) -> CartPlant {
        CartPlant {
            params,
            command_bias: 0.0,
            state,
        }
    }

    /// The same plant with `command_bias` (volt-equivalent) added to every command.
    pub fn with_command_bias(mut self, command_bias: f64) -> CartPlant {
        self.set_command_bias(command_bias);
        self
    }

    /// The servo's command offset, in volt-equivalent.
    pub fn command_bias(&self) -> f64 {
        self.command_bias
    }

    /// Change the servo's command offset (a non-finite value is no offset).
    pub fn set_command_bias(&mut self, command_bias: f64) {
        self.command_bias = if command_bias.is_finite() {
            command_bias
        } else {
            0.0
        };
    }

    /// The rate of the state now with command `u` held: the derivative the next step starts
    /// from, the servo's offset and the end stops included.
    pub fn derivative(&self, u: f64) -> State {
        self.params
            .derivative_with_bias(&self.state, u, self.command_bias)
    }

    /// The parameters.
    pub fn params(&self) -> &CartParams {
        &self.params
    }

    /// The parameters, to change them while running (the drive's vendor objects do).
    pub fn params_mut(&mut self) -> &mut CartParams {
        &mut self.params
    }

    /// The state `[x, ẋ, φ, φ̇]`.
    pub fn state(&self) -> State {
        self.state
    }

    /// Overwrite the state.
    pub fn set_state(&mut self, state: State) {
        self.state = state;
    }

    /// Add `delta_rad_s` to the pendulum's angular velocity.
    pub fn kick(&mut self, delta_rad_s: f64) {
        if delta_rad_s.is_finite() {
            self.state[3] += delta_rad_s;
        }
    }

    /// Advance by `h` seconds with command `u` (volt-equivalent) held.
    pub fn step(&mut self, u: f64, h: f64) -> StepReport {
        let p = self.params;
        let bias = self.command_bias;
        let mut next = rk4_step(|s| p.derivative_with_bias(s, u, bias), &self.state, h);
        let mut hit_end_stop = false;
        let stop = p.end_stop_m();
        if (next[0] >= stop && next[1] > 0.0) || (next[0] <= -stop && next[1] < 0.0) {
            // Inelastic stop: the cart's velocity drops to zero at once and the pendulum,
            // l_e·Δφ̇ = −Δẋ·cos φ, takes the impulse.
            next[0] = next[0].clamp(-stop, stop);
            next[3] += next[1] * next[2].cos() / p.equivalent_length_m();
            next[1] = 0.0;
            hit_end_stop = true;
        }
        self.state = next;
        StepReport {
            beyond_limit: next[0].abs() >= p.rail_limit_m,
            hit_end_stop,
        }
    }
}

#[cfg(test)]
mod test {
    use super::*;
    use crate::numerical_jacobian;

    /// Document 000's A and B with l = 0.225, T = 0.01, K = 1, g = 9.81 (docs/sources.md).
    fn document_matrices() -> ([[f64; 4]; 4], [f64; 4]) {
        let (l, t, k, g) = (0.225, 0.01, 1.0, 9.81);
        (
            [
                [0.0, 1.0, 0.0, 0.0],
                [0.0, -1.0 / t, 0.0, 0.0],
                [0.0, 0.0, 0.0, 1.0],
                [0.0, 1.0 / (l * t), g / l, 0.0],
            ],
            [0.0, k / t, 0.0, -k / (l * t)],
        )
    }

    fn unlimited() -> CartParams {
        CartParams {
            velocity_limit_m_s: 1e9,
            acceleration_limit_m_s2: 1e9,
            rail_limit_m: 1e9,
            ..CartParams::document_000()
        }
    }

    #[test]
    fn servo_step_matches_first_order_lag() {
        let p = unlimited();
        let mut plant = CartPlant::new(p, [0.0; 4]);
        let h = 1e-3;
        let u = 0.5;
        let mut worst: f64 = 0.0;
        for k in 1..=200 {
            plant.step(u, h);
            let t = k as f64 * h;
            let exact = u * p.servo_gain * (1.0 - (-t / p.servo_time_constant_s).exp());
            worst = worst.max((plant.state()[1] - exact).abs() / (u * p.servo_gain));
            // Position: the integral of the lag response.
            let x_exact = u
                * p.servo_gain
                * (t - p.servo_time_constant_s * (1.0 - (-t / p.servo_time_constant_s).exp()));
            let x_error = (plant.state()[0] - x_exact).abs();
            assert!(
                x_error < 1e-8,
                "x at {t}: {} vs {x_exact}",
                plant.state()[0]
            );
        }
        eprintln!("servo step response at 1 kHz: worst relative error {worst:.3e}");
        assert!(worst < 1e-3, "relative step-response error {worst}");
        // RK4's own error at h/T = 0.1 is e^(−0.1) − R(−0.1) ≈ 8e−8 per step: far below 1e−3.
        assert!(worst < 1e-6, "relative step-response error {worst}");
    }

    #[test]
    fn linearisation_at_upright_is_document_000() {
        let p = CartParams::document_000();
        let (a, b) = numerical_jacobian(|s, u| p.derivative(s, u), &[0.0; 4], 0.0, 1e-6);
        let (a_doc, b_doc) = document_matrices();
        let (a_lin, b_lin) = p.linearised();
        for i in 0..4 {
            for j in 0..4 {
                assert!(
                    (a[i][j] - a_doc[i][j]).abs() < 1e-6,
                    "A[{i}][{j}] = {}",
                    a[i][j]
                );
                assert_eq!(a_lin[i][j], a_doc[i][j], "A[{i}][{j}]");
            }
            assert!((b[i] - b_doc[i]).abs() < 1e-6, "B[{i}] = {}", b[i]);
            assert_eq!(b_lin[i], b_doc[i]);
        }
        // The printed numbers themselves.
        assert!((a[3][1] - 444.444).abs() < 1e-3);
        assert!((a[3][2] - 43.6).abs() < 1e-9);
        assert!((b[3] + 444.444).abs() < 1e-3);
    }

    fn energy_drift(p: CartParams, initial: State, u: f64) -> f64 {
        let mut plant = CartPlant::new(p, initial);
        let e0 = p.pendulum_energy_per_kg(&plant.state());
        let mut worst: f64 = 0.0;
        for _ in 0..10_000 {
            plant.step(u, 1e-3);
            let e = p.pendulum_energy_per_kg(&plant.state());
            worst = worst.max((e - e0).abs() / e0);
        }
        worst
    }

    #[test]
    fn frictionless_pendulum_conserves_energy_with_cart_at_rest() {
        // Swinging through the bottom, 115° from upright: a large, strongly nonlinear swing.
        let drift = energy_drift(unlimited(), [0.0, 0.0, 2.0, 0.0], 0.0);
        eprintln!("pendulum energy drift over 10 s at 1 kHz, cart at rest: {drift:.3e}");
        assert!(drift < 1e-6, "relative energy drift {drift}");
        // Almost over the top, near the separatrix where the period is long.
        let drift = energy_drift(unlimited(), [0.0, 0.0, 0.3, 0.0], 0.0);
        assert!(drift < 1e-6, "relative energy drift {drift}");
    }

    #[test]
    fn frictionless_pendulum_conserves_energy_on_a_cart_at_constant_velocity() {
        let p = unlimited();
        let u = 0.4;
        // Start in the servo's steady state, ẋ = K·u: no cart acceleration ever.
        let drift = energy_drift(p, [0.1, p.servo_gain * u, 2.5, 1.0], u);
        assert!(drift < 1e-6, "relative energy drift {drift}");
        let rod = CartParams {
            pendulum_model: PendulumModel::Rod,
            ..p
        };
        let drift = energy_drift(rod, [0.1, rod.servo_gain * u, 2.5, 1.0], u);
        assert!(drift < 1e-6, "rod: relative energy drift {drift}");
    }

    #[test]
    fn pivot_friction_dissipates() {
        let p = CartParams {
            pivot_friction_per_s: 0.5,
            ..unlimited()
        };
        let mut plant = CartPlant::new(p, [0.0, 0.0, 2.0, 0.0]);
        let e0 = p.pendulum_energy_per_kg(&plant.state());
        let mut previous = e0;
        for _ in 0..10 {
            for _ in 0..100 {
                plant.step(0.0, 1e-3);
            }
            let e = p.pendulum_energy_per_kg(&plant.state());
            assert!(e < previous, "energy must fall: {e} after {previous}");
            previous = e;
        }
        assert!(previous < 0.7 * e0);
    }

    #[test]
    fn rod_swings_slower_than_point_mass() {
        // Small oscillations hanging down: ω² = g/l_e.
        let p = CartParams {
            pendulum_model: PendulumModel::Rod,
            ..unlimited()
        };
        let (a, _) = p.linearised();
        assert!((a[3][2] - 9.81 / (0.3)).abs() < 1e-12);
    }

    #[test]
    fn command_is_saturated() {
        let p = CartParams {
            acceleration_limit_m_s2: 1e9,
            ..CartParams::document_000()
        };
        let mut a = CartPlant::new(p, [0.0; 4]);
        let mut b = CartPlant::new(p, [0.0; 4]);
        for _ in 0..50 {
            a.step(10.0, 1e-3);
            b.step(1000.0, 1e-3);
        }
        assert_eq!(a.state(), b.state(), "beyond ±10 V the command is clipped");
        let mut c = CartPlant::new(p, [0.0; 4]);
        c.step(f64::NAN, 1e-3);
        assert_eq!(c.state(), [0.0; 4], "a non-finite command is no command");
    }

    #[test]
    fn velocity_and_acceleration_are_saturated() {
        let p = CartParams {
            rail_limit_m: 10.0,
            ..CartParams::document_000()
        };
        let mut plant = CartPlant::new(p, [0.0; 4]);
        let mut previous_v = 0.0;
        for _ in 0..500 {
            plant.step(10.0, 1e-3);
            let v = plant.state()[1];
            assert!(
                (v - previous_v) / 1e-3 <= p.acceleration_limit_m_s2 + 1e-9,
                "acceleration {}",
                (v - previous_v) / 1e-3
            );
            assert!(v <= p.velocity_limit_m_s + 1e-12, "velocity {v}");
            previous_v = v;
        }
        // 3 m/s at 60 m/s² takes 50 ms, then the lag closes in on the limit.
        assert!((plant.state()[1] - p.velocity_limit_m_s).abs() < 1e-6);
    }

    #[test]
    fn rail_limit_is_reported_and_end_stop_holds() {
        let p = CartParams::document_000();
        let mut plant = CartPlant::new(p, [0.4, 0.0, 0.0, 0.0]);
        let mut first_limit = None;
        let mut hit = false;
        for k in 0..2000 {
            let report = plant.step(1.0, 1e-3);
            if report.beyond_limit && first_limit.is_none() {
                first_limit = Some(k);
                assert!(plant.state()[0] >= p.rail_limit_m);
                assert!(plant.state()[0] < p.rail_limit_m + 0.002);
            }
            hit |= report.hit_end_stop;
            assert!(plant.state()[0] <= p.end_stop_m());
        }
        // 0.1 m at 1 m/s (after the 10 ms lag): about 110 steps.
        let k = first_limit.expect("limit reached");
        assert!((105..=115).contains(&k), "limit after {k} steps");
        assert!(hit, "end stop struck");
        assert_eq!(plant.state()[0], p.end_stop_m());
        assert_eq!(plant.state()[1], 0.0);
        // The stop jolted the pendulum: the cart stopping from +1 m/s throws it forward (φ̇ > 0).
        assert!(plant.state()[3] != 0.0);
    }

    #[test]
    fn end_stop_impulse_has_the_right_size() {
        let p = CartParams {
            velocity_limit_m_s: 10.0,
            ..CartParams::document_000()
        };
        // Moving at 1 m/s, 0.1 mm before the stop, pendulum upright at rest.
        let mut plant = CartPlant::new(p, [p.end_stop_m() - 1e-4, 1.0, 0.0, 0.0]);
        let report = plant.step(1.0, 1e-3);
        assert!(report.hit_end_stop && report.beyond_limit);
        // l·Δφ̇ = −Δẋ·cos φ with Δẋ = −1 m/s.
        assert!((plant.state()[3] - 1.0 / p.length_m).abs() < 1e-3);
    }

    #[test]
    fn command_bias_offsets_the_servo_and_only_the_plant() {
        let p = unlimited();
        let mut biased = CartPlant::new(p, [0.0; 4]).with_command_bias(0.03);
        let mut plain = CartPlant::new(p, [0.0; 4]);
        for _ in 0..1000 {
            biased.step(0.1, 1e-3);
            plain.step(0.13, 1e-3);
        }
        // K·(u + b): the offset adds to the command before the gain.
        assert_eq!(biased.state(), plain.state());
        assert!(
            (biased.state()[1] - 0.13).abs() < 1e-9,
            "{:?}",
            biased.state()
        );
        assert_eq!(biased.command_bias(), 0.03);
        biased.set_command_bias(f64::NAN);
        assert_eq!(biased.command_bias(), 0.0, "a non-finite offset is none");
    }

    #[test]
    fn table_keys_and_defaults_are_the_configurations() {
        let p: CartParams = toml::from_str("servo_gain = 0.8\npendulum_model = \"rod\"\n").unwrap();
        assert_eq!(
            p,
            CartParams {
                servo_gain: 0.8,
                pendulum_model: PendulumModel::Rod,
                ..CartParams::document_000()
            }
        );
        let text = toml::to_string(&CartParams::document_000()).unwrap();
        assert!(
            text.starts_with("length_m = 0.225\nservo_time_constant_s = 0.01\n"),
            "{text}"
        );
        assert!(text.contains("pendulum_model = \"point-mass\"\n"), "{text}");
        assert_eq!(
            toml::from_str::<CartParams>(&text).unwrap(),
            CartParams::default()
        );
        let err = toml::from_str::<CartParams>("servo_gain_factor = 1.3\n").unwrap_err();
        assert!(err.to_string().contains("servo_gain_factor"), "{err}");
    }
}
