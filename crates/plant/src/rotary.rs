//! Document 001's plant: a rotary (Furuta) pendulum on a DC motor driven by voltage.
//!
//! The motor turns an arm (angle θ); the pendulum (angle α from upright) hangs at the arm's
//! end. The document's Lagrangian (section 3.2),
//!
//! ```text
//! T = ½·J_eq·θ̇² + ½·J_p·α̇² + ½·M_p·(r·θ̇ − l_p·α̇·cos α)² + ½·M_p·(l_p·α̇·sin α)²
//!   = ½·a·θ̇² + ½·c·α̇² − b·cos α·θ̇·α̇
//! V = d·cos α
//! a = J_eq + M_p·r²,  b = M_p·l_p·r,  c = J_p + M_p·l_p²,  d = M_p·g·l_p
//! ```
//!
//! gives, with the motor torque `τ = K_t·(V_m − K_m·θ̇)/R_m = e·V_m − f·θ̇`, the nonlinear
//! equations of motion
//!
//! ```text
//! a·θ̈ − b·cos α·α̈ + b·sin α·α̇² = e·V_m − (f + B_r)·θ̇ + τ_friction
//! c·α̈ − b·cos α·θ̈ − d·sin α    = −B_p·α̇
//! ```
//!
//! and at α = 0 the document's linear model `M·[θ̈; α̈] = [e·V − f·θ̇; d·α]`,
//! `M = [[a, −b], [−b, c]]`. The model is written in these six lumped numbers; two sets are
//! provided for the same equations:
//!
//! - [`RotaryParams::printed`]: fitted so that the linearisation reproduces the printed numeric
//!   A, B — the model of record (see its documentation for the fit and its residuals);
//! - [`RotaryParams::physical`]: computed from the printed physical table with the measured
//!   J_p. Its linearisation does not match the printed A, B (`A[2][1]` ≈ 289.6, not 77.26).
//!
//! Static friction of the arm (the document measured a 1.83 V breakaway) is Coulomb friction
//! of torque `e·V_breakaway`: an arm at rest stays at rest while the torque needed to hold it
//! is below that; a moving arm feels the same torque against its motion and sticks when its
//! velocity crosses zero within a step.

use serde::{Deserialize, Serialize};

use super::{STATE_DIM, State, StepReport, rk4_step};

/// The printed linear model of document 001, entry by entry: `A[2][1]`.
///
/// The others: `A[3][1]`, `A[2][2]`, `A[3][2]`, `B[2]`, `B[3]`.
pub const PRINTED_A21: f64 = 77.26;
/// Printed `A[3][1]`.
pub const PRINTED_A31: f64 = 83.37;
/// Printed `A[2][2]`.
pub const PRINTED_A22: f64 = -0.573;
/// Printed `A[3][2]`.
pub const PRINTED_A32: f64 = -0.244;
/// Printed `B[2]`.
pub const PRINTED_B2: f64 = 17.19;
/// Printed `B[3]`.
pub const PRINTED_B3: f64 = 7.31;

/// Least-squares fit of the structure to the printed numbers: `B[2]`.
///
/// The structure forces `A[2][2] = −k·B[2]` and `A[3][2] = −k·B[3]` with one `k = f/e`;
/// `A[2][1]`, `A[3][1]` are free and fitted exactly. Minimising the residuals in units of each
/// entry's last printed digit (0.001 for `A[·][2]`, 0.01 for B) over `k`, `B[2]`, `B[3]` gives
/// these three.
pub const FIT_B2: f64 = 17.189_639_773_812_51;
/// Least-squares fit: `B[3]` (see [`FIT_B2`]).
pub const FIT_B3: f64 = 7.310_846_982_414_181;
/// Least-squares fit: the effective back-EMF constant `k = f/e`, in V·s/rad (see [`FIT_B2`]).
pub const FIT_BACK_EMF: f64 = 0.033_340_317_351_597_63;

/// Document 001's physical parameter table (section 2.3), SI units.
///
/// What the design's physical model and the emulated truth are written in; by default the
/// printed table with the measured J_p.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RotaryPhysical {
    /// J_eq: arm inertia about the motor axis, kg·m².
    pub arm_inertia_kg_m2: f64,
    /// M_p: pendulum mass (link and weight), kg.
    pub pendulum_mass_kg: f64,
    /// r: motor axis to pendulum pivot, m.
    pub arm_length_m: f64,
    /// l_p: pendulum pivot to centre of mass, m.
    pub pendulum_com_m: f64,
    /// J_p: pendulum inertia about its pivot, kg·m².
    pub pendulum_inertia_kg_m2: f64,
    /// g, m/s².
    pub gravity_m_s2: f64,
    /// K_t: motor torque constant, N·m/A.
    pub torque_constant_n_m_a: f64,
    /// K_m: back-EMF constant, V·s/rad.
    pub back_emf_v_s_rad: f64,
    /// R_m: armature resistance, Ω.
    pub resistance_ohm: f64,
    /// B_r: viscous damping of the arm, N·m·s/rad.
    pub arm_damping_n_m_s_rad: f64,
    /// B_p: viscous damping of the pendulum, N·m·s/rad.
    pub pendulum_damping_n_m_s_rad: f64,
}

impl RotaryPhysical {
    /// The printed table with the measured J_p = M_p·g·l_p/(4π²f²), f = 3 cycles / 1.25 s.
    pub fn document_001() -> RotaryPhysical {
        let (mass, gravity, com) = (0.027, 9.8, 0.153);
        RotaryPhysical {
            arm_inertia_kg_m2: 1.84e-5,
            pendulum_mass_kg: mass,
            arm_length_m: 0.0826,
            pendulum_com_m: com,
            pendulum_inertia_kg_m2: measured_pendulum_inertia(mass, gravity, com, 3.0 / 1.25),
            gravity_m_s2: gravity,
            torque_constant_n_m_a: 0.03334,
            back_emf_v_s_rad: 0.03334,
            resistance_ohm: 8.7,
            arm_damping_n_m_s_rad: 0.0,
            pendulum_damping_n_m_s_rad: 0.0,
        }
    }
}

impl Default for RotaryPhysical {
    fn default() -> Self {
        RotaryPhysical::document_001()
    }
}

/// Pendulum inertia about the pivot from its small-swing frequency: `M·g·l/(4π²f²)`.
pub fn measured_pendulum_inertia(mass_kg: f64, gravity: f64, com_m: f64, frequency_hz: f64) -> f64 {
    mass_kg * gravity * com_m / (4.0 * core::f64::consts::PI.powi(2) * frequency_hz.powi(2))
}

/// Document 001's "theoretical" pendulum inertia `⅓M₁L₁² + M₂L₁² + M₂L₁L₂ + ⅓M₂L₂²` of a link
/// (mass M₁, length L₁) carrying a weight (M₂, L₂).
///
/// With the printed masses and lengths this is ≈ 1.479e−3 kg·m²; the document prints
/// 6.9757e−4, which does not follow from its own formula.
pub fn theoretical_pendulum_inertia(
    link_mass_kg: f64,
    link_length_m: f64,
    weight_mass_kg: f64,
    weight_length_m: f64,
) -> f64 {
    let (m1, l1, m2, l2) = (link_mass_kg, link_length_m, weight_mass_kg, weight_length_m);
    m1 * l1 * l1 / 3.0 + m2 * l1 * l1 + m2 * l1 * l2 + m2 * l2 * l2 / 3.0
}

/// Which of document 001's models of the rotary plant is "the" model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RotaryModel {
    /// Document 001's printed numeric A, B (the model of record): [`RotaryParams::printed`].
    #[default]
    Printed,
    /// Derived from document 001's physical table (does not match the printed A, B):
    /// [`RotaryParams::physical`].
    Physical,
}

/// The rotary plant as the configuration names it (the `[plant.rotary]` table): one of
/// document 001's models, the drive's voltage limit, the arm's static friction and travel.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RotarySpec {
    pub model: RotaryModel,
    /// Voltage saturation, in V (±).
    pub voltage_limit_v: f64,
    /// Static friction breakaway voltage of the arm, in V (0 = none; the document measured 1.83).
    pub breakaway_voltage_v: f64,
    /// Arm travel limit, in rad (±): beyond it the drive faults with EMCY 0xFF00.
    pub arm_limit_rad: f64,
}

impl Default for RotarySpec {
    fn default() -> Self {
        RotarySpec {
            model: RotaryModel::Printed,
            voltage_limit_v: 10.0,
            breakaway_voltage_v: 0.0,
            arm_limit_rad: 3.0,
        }
    }
}

impl RotarySpec {
    /// The lumped parameters of the chosen model with these limits and friction.
    pub fn params(&self) -> RotaryParams {
        let base = match self.model {
            RotaryModel::Printed => RotaryParams::printed(),
            RotaryModel::Physical => RotaryParams::physical(),
        };
        RotaryParams {
            voltage_limit_v: self.voltage_limit_v,
            breakaway_voltage_v: self.breakaway_voltage_v,
            arm_limit_rad: self.arm_limit_rad,
            ..base
        }
    }

    /// The physical table both models are read against: document 001's.
    pub fn physical(&self) -> RotaryPhysical {
        RotaryPhysical::document_001()
    }
}

/// The lumped parameters of the Furuta equations and the drive's limits.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RotaryParams {
    /// a = J_eq + M_p·r², kg·m².
    pub arm_inertia_kg_m2: f64,
    /// b = M_p·l_p·r, kg·m².
    pub coupling_kg_m2: f64,
    /// c = J_p + M_p·l_p², kg·m².
    pub pendulum_inertia_kg_m2: f64,
    /// d = M_p·g·l_p, N·m.
    pub gravity_torque_n_m: f64,
    /// e = K_t/R_m, N·m/V.
    pub torque_per_volt: f64,
    /// f = K_t·K_m/R_m, N·m·s/rad.
    pub back_emf_damping: f64,
    /// B_r, N·m·s/rad.
    pub arm_damping_n_m_s_rad: f64,
    /// B_p, N·m·s/rad.
    pub pendulum_damping_n_m_s_rad: f64,
    /// Voltage saturation ±, V.
    pub voltage_limit_v: f64,
    /// Static friction breakaway voltage of the arm, V (0 = no static friction).
    pub breakaway_voltage_v: f64,
    /// Arm travel limit ±, rad.
    pub arm_limit_rad: f64,
}

/// Why a linear model cannot be turned into Furuta parameters.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinearModelError {
    /// An entry is not a finite positive number.
    NotPositive,
    /// `B[2]/B[3] ≤ A[2][1]/A[3][1]`: no positive-definite mass matrix has that
    /// linearisation.
    NotPositiveDefinite,
}

impl core::fmt::Display for LinearModelError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            LinearModelError::NotPositive => {
                f.write_str("A[2][1], A[3][1], B[2], B[3], k and e must be finite and > 0")
            }
            LinearModelError::NotPositiveDefinite => f.write_str(
                "B[2]/B[3] must exceed A[2][1]/A[3][1] for a positive-definite mass matrix",
            ),
        }
    }
}

impl std::error::Error for LinearModelError {}

impl RotaryParams {
    /// The lumped parameters of a physical parameter set.
    pub fn from_physical(p: &RotaryPhysical) -> RotaryParams {
        RotaryParams {
            arm_inertia_kg_m2: p.arm_inertia_kg_m2 + p.pendulum_mass_kg * p.arm_length_m.powi(2),
            coupling_kg_m2: p.pendulum_mass_kg * p.pendulum_com_m * p.arm_length_m,
            pendulum_inertia_kg_m2: p.pendulum_inertia_kg_m2
                + p.pendulum_mass_kg * p.pendulum_com_m.powi(2),
            gravity_torque_n_m: p.pendulum_mass_kg * p.gravity_m_s2 * p.pendulum_com_m,
            torque_per_volt: p.torque_constant_n_m_a / p.resistance_ohm,
            back_emf_damping: p.torque_constant_n_m_a * p.back_emf_v_s_rad / p.resistance_ohm,
            arm_damping_n_m_s_rad: p.arm_damping_n_m_s_rad,
            pendulum_damping_n_m_s_rad: p.pendulum_damping_n_m_s_rad,
            voltage_limit_v: 10.0,
            breakaway_voltage_v: 0.0,
            arm_limit_rad: 3.0,
        }
    }

    /// The undamped parameters whose linearisation at upright is the given one.
    ///
    /// The equations are invariant under scaling all six lumped numbers together, so the
    /// scale is fixed by the motor's `torque_per_volt` (e); the linear entries fix the rest:
    /// `b/a = A21/A31`, `c/b = B2/B3`, `B3 = b·e/(a·c − b²)`, `d = A21·(a·c − b²)/b`,
    /// `f = k·e` where `A22 = −k·B2`, `A32 = −k·B3`.
    ///
    /// # Errors
    /// Non-positive entries, or entries that no positive-definite mass matrix produces.
    pub fn from_linear_model(
        a21: f64,
        a31: f64,
        b2: f64,
        b3: f64,
        back_emf: f64,
        torque_per_volt: f64,
    ) -> Result<RotaryParams, LinearModelError> {
        let all = [a21, a31, b2, b3, back_emf, torque_per_volt];
        if !all.iter().all(|v| v.is_finite() && *v > 0.0) {
            return Err(LinearModelError::NotPositive);
        }
        let b_over_a = a21 / a31;
        let c_over_b = b2 / b3;
        let excess = c_over_b / b_over_a - 1.0;
        if excess <= 0.0 || !excess.is_finite() {
            return Err(LinearModelError::NotPositiveDefinite);
        }
        let coupling = torque_per_volt / (b3 * excess);
        let arm = coupling / b_over_a;
        let pendulum = c_over_b * coupling;
        let det = arm * pendulum - coupling * coupling;
        Ok(RotaryParams {
            arm_inertia_kg_m2: arm,
            coupling_kg_m2: coupling,
            pendulum_inertia_kg_m2: pendulum,
            gravity_torque_n_m: a21 * det / coupling,
            torque_per_volt,
            back_emf_damping: back_emf * torque_per_volt,
            arm_damping_n_m_s_rad: 0.0,
            pendulum_damping_n_m_s_rad: 0.0,
            voltage_limit_v: 10.0,
            breakaway_voltage_v: 0.0,
            arm_limit_rad: 3.0,
        })
    }

    /// The model of record: effective parameters whose linearisation is document 001's
    /// printed A, B as closely as the structure allows.
    ///
    /// The printed six numbers over-determine the five the structure has, so they were fitted
    /// by least squares in units of each entry's last printed digit (see [`FIT_B2`]), with the
    /// scale fixed by the printed motor's e = K_t/R_m = 0.03334/8.7. Residuals, fitted minus
    /// printed, in last-digit units: `A[2][1]` 0, `A[3][1]` 0, `A[2][2]` −0.108, `A[3][2]` +0.254,
    /// `B[2]` −0.036, `B[3]` +0.085 — every entry rounds to the printed digits. The fitted k =
    /// 0.033340 V·s/rad equals the table's K_m, and the fitted b and d agree with M_p·l_p·r and
    /// M_p·g·l_p of the table to 0.1 %: the printed model is the physical one with different
    /// inertias, a ≈ 3.680e−4 (as if J_eq were 1.84e−4 rather than 1.84e−5) and
    /// c ≈ 8.018e−4 (J_p ≈ 1.697e−4 rather than the measured 1.780e−4).
    pub fn printed() -> RotaryParams {
        let torque_per_volt = 0.03334 / 8.7;
        match RotaryParams::from_linear_model(
            PRINTED_A21,
            PRINTED_A31,
            FIT_B2,
            FIT_B3,
            FIT_BACK_EMF,
            torque_per_volt,
        ) {
            Ok(params) => params,
            // The constants above satisfy both conditions; this arm is unreachable.
            Err(_) => RotaryParams::physical(),
        }
    }

    /// The second model: document 001's physical table with the measured J_p.
    pub fn physical() -> RotaryParams {
        RotaryParams::from_physical(&RotaryPhysical::document_001())
    }

    /// These parameters with the physical table changed from `from` to `to`: each lumped
    /// number moves by the difference the change makes to it.
    ///
    /// For the physical model that is the lumped set of `to` (to round-off); the printed
    /// model keeps its fitted deviations from the table and takes the change on top. The
    /// limits and the static friction stay. Equal tables leave every number exactly as it is.
    pub fn with_physical_change(&self, from: &RotaryPhysical, to: &RotaryPhysical) -> RotaryParams {
        let (old, new) = (
            RotaryParams::from_physical(from),
            RotaryParams::from_physical(to),
        );
        let moved = |value: f64, old: f64, new: f64| value + (new - old);
        RotaryParams {
            arm_inertia_kg_m2: moved(
                self.arm_inertia_kg_m2,
                old.arm_inertia_kg_m2,
                new.arm_inertia_kg_m2,
            ),
            coupling_kg_m2: moved(self.coupling_kg_m2, old.coupling_kg_m2, new.coupling_kg_m2),
            pendulum_inertia_kg_m2: moved(
                self.pendulum_inertia_kg_m2,
                old.pendulum_inertia_kg_m2,
                new.pendulum_inertia_kg_m2,
            ),
            gravity_torque_n_m: moved(
                self.gravity_torque_n_m,
                old.gravity_torque_n_m,
                new.gravity_torque_n_m,
            ),
            torque_per_volt: moved(
                self.torque_per_volt,
                old.torque_per_volt,
                new.torque_per_volt,
            ),
            back_emf_damping: moved(
                self.back_emf_damping,
                old.back_emf_damping,
                new.back_emf_damping,
            ),
            arm_damping_n_m_s_rad: moved(
                self.arm_damping_n_m_s_rad,
                old.arm_damping_n_m_s_rad,
                new.arm_damping_n_m_s_rad,
            ),
            pendulum_damping_n_m_s_rad: moved(
                self.pendulum_damping_n_m_s_rad,
                old.pendulum_damping_n_m_s_rad,
                new.pendulum_damping_n_m_s_rad,
            ),
            ..*self
        }
    }

    /// The static (and kinetic) friction torque of the arm, in N·m.
    pub fn friction_torque_n_m(&self) -> f64 {
        self.torque_per_volt * self.breakaway_voltage_v
    }

    fn saturate(&self, volts: f64) -> f64 {
        if volts.is_finite() {
            volts.clamp(-self.voltage_limit_v, self.voltage_limit_v)
        } else {
            0.0
        }
    }

    /// The state derivative with a given friction torque on the arm, voltage saturated.
    fn derivative_with(&self, s: &State, volts: f64, friction_n_m: f64) -> State {
        let [_, alpha, theta_dot, alpha_dot] = *s;
        let (sin, cos) = alpha.sin_cos();
        let (a, b, c) = (
            self.arm_inertia_kg_m2,
            self.coupling_kg_m2,
            self.pendulum_inertia_kg_m2,
        );
        let torque = self.torque_per_volt * self.saturate(volts)
            - (self.back_emf_damping + self.arm_damping_n_m_s_rad) * theta_dot
            + friction_n_m;
        let arm_rhs = torque - b * sin * alpha_dot * alpha_dot;
        let pendulum_rhs =
            self.gravity_torque_n_m * sin - self.pendulum_damping_n_m_s_rad * alpha_dot;
        let det = a * c - b * b * cos * cos;
        [
            theta_dot,
            alpha_dot,
            (c * arm_rhs + b * cos * pendulum_rhs) / det,
            (b * cos * arm_rhs + a * pendulum_rhs) / det,
        ]
    }

    /// The state derivative `ẋ = f(x, V_m)` without static friction.
    pub fn derivative(&self, s: &State, volts: f64) -> State {
        self.derivative_with(s, volts, 0.0)
    }

    /// The derivative while static friction holds the arm: only the pendulum moves.
    fn derivative_arm_held(&self, s: &State) -> State {
        let [_, alpha, _, alpha_dot] = *s;
        let accel = (self.gravity_torque_n_m * alpha.sin()
            - self.pendulum_damping_n_m_s_rad * alpha_dot)
            / self.pendulum_inertia_kg_m2;
        [0.0, alpha_dot, 0.0, accel]
    }

    /// The torque static friction must supply to hold an arm at rest, negated: positive when
    /// the arm is driven towards positive θ.
    fn holding_torque(&self, s: &State, volts: f64) -> f64 {
        let [_, alpha, _, alpha_dot] = *s;
        let (sin, cos) = alpha.sin_cos();
        let alpha_accel = self.derivative_arm_held(s)[3];
        self.torque_per_volt * self.saturate(volts) + self.coupling_kg_m2 * cos * alpha_accel
            - self.coupling_kg_m2 * sin * alpha_dot * alpha_dot
    }

    /// The analytic linearisation at upright and rest: `(A, B)`.
    pub fn linearised(&self) -> ([[f64; STATE_DIM]; STATE_DIM], [f64; STATE_DIM]) {
        let (a, b, c, d) = (
            self.arm_inertia_kg_m2,
            self.coupling_kg_m2,
            self.pendulum_inertia_kg_m2,
            self.gravity_torque_n_m,
        );
        let det = a * c - b * b;
        let arm_damping_n_m_s_rad = self.back_emf_damping + self.arm_damping_n_m_s_rad;
        let e = self.torque_per_volt;
        let bp = self.pendulum_damping_n_m_s_rad;
        (
            [
                [0.0, 0.0, 1.0, 0.0],
                [0.0, 0.0, 0.0, 1.0],
                [
                    0.0,
                    b * d / det,
                    -c * arm_damping_n_m_s_rad / det,
                    -b * bp / det,
                ],
                [
                    0.0,
                    a * d / det,
                    -b * arm_damping_n_m_s_rad / det,
                    -a * bp / det,
                ],
            ],
            [0.0, 0.0, c * e / det, b * e / det],
        )
    }

    /// Total mechanical energy, in J, zero with the pendulum hanging at rest.
    ///
    /// Conserved with no voltage, no back-EMF and no damping.
    pub fn energy_j(&self, s: &State) -> f64 {
        let [_, alpha, theta_dot, alpha_dot] = *s;
        0.5 * self.arm_inertia_kg_m2 * theta_dot * theta_dot
            + 0.5 * self.pendulum_inertia_kg_m2 * alpha_dot * alpha_dot
            - self.coupling_kg_m2 * alpha.cos() * theta_dot * alpha_dot
            + self.gravity_torque_n_m * (1.0 + alpha.cos())
    }

    /// Generalised momentum of the arm, `∂T/∂θ̇ = a·θ̇ − b·cos α·α̇`, in kg·m²/s.
    ///
    /// θ is cyclic, so this is conserved when no torque acts on the arm.
    pub fn arm_momentum(&self, s: &State) -> f64 {
        self.arm_inertia_kg_m2 * s[2] - self.coupling_kg_m2 * s[1].cos() * s[3]
    }
}

/// The rotary plant with its state `[θ, α, θ̇, α̇]`.
#[derive(Debug, Clone, PartialEq)]
pub struct RotaryPlant {
    params: RotaryParams,
    state: State,
    /// Static friction holds the arm (only with a breakaway voltage).
    stuck: bool,
}

impl RotaryPlant {
    /// A plant at `state`; an arm at rest starts held by static friction.
    pub fn new(params: RotaryParams, state: State) -> RotaryPlant {
        RotaryPlant {
            params,
            state,
            stuck: state[2] == 0.0,
        }
    }

    /// The parameters.
    pub fn params(&self) -> &RotaryParams {
        &self.params
    }

    /// The state `[θ, α, θ̇, α̇]`.
    pub fn state(&self) -> State {
        self.state
    }

    /// Whether static friction currently holds the arm.
    pub fn arm_stuck(&self) -> bool {
        self.params.breakaway_voltage_v > 0.0 && self.stuck
    }

    /// Add `delta_rad_s` to the pendulum's angular velocity.
    pub fn kick(&mut self, delta_rad_s: f64) {
        if delta_rad_s.is_finite() {
            self.state[3] += delta_rad_s;
        }
    }

    /// Advance by `h` seconds with motor voltage `volts` held.
    pub fn step(&mut self, volts: f64, h: f64) -> StepReport {
        let p = self.params;
        let friction = p.friction_torque_n_m();
        if friction <= 0.0 {
            self.state = rk4_step(|s| p.derivative(s, volts), &self.state, h);
        } else {
            self.step_with_friction(volts, h, friction);
        }
        StepReport {
            beyond_limit: self.state[0].abs() >= p.arm_limit_rad,
            hit_end_stop: false,
        }
    }

    /// The rate of the state now with `volts` held: the derivative the next step starts
    /// from, static friction included.
    pub fn derivative(&self, volts: f64) -> State {
        let p = &self.params;
        let friction = p.friction_torque_n_m();
        if friction <= 0.0 {
            return p.derivative(&self.state, volts);
        }
        match self.sliding_direction(volts, friction) {
            None => p.derivative_arm_held(&self.state),
            Some(direction) => p.derivative_with(&self.state, volts, -friction * direction),
        }
    }

    /// With static friction: the sign of the arm's motion over the next step, or `None`
    /// while friction holds it.
    fn sliding_direction(&self, volts: f64, friction: f64) -> Option<f64> {
        if self.stuck {
            let drive = self.params.holding_torque(&self.state, volts);
            (drive.abs() > friction).then(|| drive.signum())
        } else {
            Some(self.state[2].signum())
        }
    }

    fn step_with_friction(&mut self, volts: f64, h: f64, friction: f64) {
        let p = self.params;
        let Some(direction) = self.sliding_direction(volts, friction) else {
            self.state = rk4_step(|s| p.derivative_arm_held(s), &self.state, h);
            return;
        };
        self.stuck = false;
        let next = rk4_step(
            |s| p.derivative_with(s, volts, -friction * direction),
            &self.state,
            h,
        );
        self.state = next;
        if next[2] * direction <= 0.0 {
            // Friction brought the arm to rest within the step: it sticks there.
            self.state[2] = 0.0;
            self.stuck = true;
        }
    }
}

#[cfg(test)]
mod test {
    use super::*;
    use crate::numerical_jacobian;

    /// Residual of an entry in units of its last printed digit.
    fn ulps(fitted: f64, printed: f64, digit: f64) -> f64 {
        (fitted - printed) / digit
    }

    fn printed_residuals(p: &RotaryParams) -> [f64; 6] {
        let (a, b) = p.linearised();
        [
            ulps(a[2][1], PRINTED_A21, 0.01),
            ulps(a[3][1], PRINTED_A31, 0.01),
            ulps(a[2][2], PRINTED_A22, 0.001),
            ulps(a[3][2], PRINTED_A32, 0.001),
            ulps(b[2], PRINTED_B2, 0.01),
            ulps(b[3], PRINTED_B3, 0.01),
        ]
    }

    #[test]
    fn measured_pendulum_inertia_is_the_documents() {
        let jp = RotaryPhysical::document_001().pendulum_inertia_kg_m2;
        assert!((jp - 1.780324e-4).abs() < 1e-10, "{jp}");
    }

    #[test]
    fn printed_fit_reproduces_every_printed_digit() {
        let r = printed_residuals(&RotaryParams::printed());
        let expected = [0.0, 0.0, -0.108, 0.254, -0.036, 0.085];
        for (i, (got, want)) in r.iter().zip(expected).enumerate() {
            assert!(got.abs() < 0.5, "entry {i} off by {got} last digits");
            assert!(
                (got - want).abs() < 1e-3,
                "entry {i}: residual {got}, documented {want}"
            );
        }
    }

    #[test]
    fn printed_fit_is_a_least_squares_minimum() {
        let cost = |p: &RotaryParams| printed_residuals(p).iter().map(|r| r * r).sum::<f64>();
        let best = RotaryParams::printed();
        let c0 = cost(&best);
        let perturbations: [fn(&mut RotaryParams, f64); 5] = [
            |p, s| p.arm_inertia_kg_m2 *= s,
            |p, s| p.coupling_kg_m2 *= s,
            |p, s| p.pendulum_inertia_kg_m2 *= s,
            |p, s| p.gravity_torque_n_m *= s,
            |p, s| p.back_emf_damping *= s,
        ];
        for (i, perturb) in perturbations.iter().enumerate() {
            for s in [1.0 + 1e-5, 1.0 - 1e-5] {
                let mut p = best;
                perturb(&mut p, s);
                assert!(cost(&p) >= c0 - 1e-9, "parameter {i} by {s}: cost falls");
            }
        }
        // The cost at the minimum: the structure cannot fit all six exactly.
        assert!((c0 - 0.0847).abs() < 1e-3, "{c0}");
    }

    #[test]
    fn printed_open_loop_eigenvalues() {
        let (a, _) = RotaryParams::printed().linearised();
        let m = nalgebra::Matrix4::from_fn(|i, j| a[i][j]);
        let mut eig: Vec<f64> = m.complex_eigenvalues().iter().map(|z| z.re).collect();
        eig.sort_by(f64::total_cmp);
        // Document 001: {0, 9.0225, −9.2489, −0.3466}.
        let printed = [-9.2489, -0.3466, 0.0, 9.0225];
        for (got, want) in eig.iter().zip(printed) {
            assert!((got - want).abs() < 2e-3, "eigenvalues {eig:?}");
        }
    }

    #[test]
    fn physical_model_linearisation_is_not_the_printed_one() {
        let (a, b) = RotaryParams::physical().linearised();
        assert!((a[2][1] - 289.6).abs() < 0.05, "{}", a[2][1]);
        // The document's formulas with J_T = J_eq·J_p + J_eq·M_p·l_p² + J_p·M_p·r².
        let p = RotaryPhysical::document_001();
        let jt = p.arm_inertia_kg_m2 * p.pendulum_inertia_kg_m2
            + p.arm_inertia_kg_m2 * p.pendulum_mass_kg * p.pendulum_com_m.powi(2)
            + p.pendulum_inertia_kg_m2 * p.pendulum_mass_kg * p.arm_length_m.powi(2);
        let mlr = p.pendulum_mass_kg * p.pendulum_com_m * p.arm_length_m;
        let c = p.pendulum_inertia_kg_m2 + p.pendulum_mass_kg * p.pendulum_com_m.powi(2);
        let g = p.torque_constant_n_m_a * p.back_emf_v_s_rad;
        let rel = |x: f64, y: f64| ((x - y) / y).abs();
        let (m, l, r) = (p.pendulum_mass_kg, p.pendulum_com_m, p.arm_length_m);
        let arm = p.arm_inertia_kg_m2 + m * r * r;
        assert!(rel(a[2][1], m * m * l * l * r * p.gravity_m_s2 / jt) < 1e-12);
        assert!(rel(a[3][1], m * l * p.gravity_m_s2 * arm / jt) < 1e-12);
        assert!(rel(a[3][2], -mlr * g / (jt * p.resistance_ohm)) < 1e-12);
        assert!(rel(a[2][2], -c * g / (jt * p.resistance_ohm)) < 1e-12);
        assert!(rel(b[2], c * p.torque_constant_n_m_a / (jt * p.resistance_ohm)) < 1e-12);
        assert!(
            rel(
                b[3],
                mlr * p.torque_constant_n_m_a / (jt * p.resistance_ohm)
            ) < 1e-12
        );
    }

    #[test]
    fn numerical_jacobian_equals_the_linear_model() {
        for p in [RotaryParams::printed(), RotaryParams::physical()] {
            let (a, b) = numerical_jacobian(|s, u| p.derivative(s, u), &[0.0; 4], 0.0, 1e-6);
            let (a_lin, b_lin) = p.linearised();
            for i in 0..4 {
                for j in 0..4 {
                    let tol = 1e-6 * a_lin[i][j].abs().max(1.0);
                    assert!((a[i][j] - a_lin[i][j]).abs() < tol, "A[{i}][{j}]");
                }
                assert!(
                    (b[i] - b_lin[i]).abs() < 1e-6 * b_lin[i].abs().max(1.0),
                    "B[{i}]"
                );
            }
        }
        // And the printed model of record, entry by entry, to its printed digits.
        let p = RotaryParams::printed();
        let (a, b) = numerical_jacobian(|s, u| p.derivative(s, u), &[0.0; 4], 0.0, 1e-6);
        let printed_a = [
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
            [0.0, 77.26, -0.573, 0.0],
            [0.0, 83.37, -0.244, 0.0],
        ];
        let printed_b = [0.0, 0.0, 17.19, 7.31];
        for i in 0..4 {
            for j in 0..4 {
                assert!(
                    (a[i][j] - printed_a[i][j]).abs() < 0.0005,
                    "A[{i}][{j}] = {}",
                    a[i][j]
                );
            }
            assert!((b[i] - printed_b[i]).abs() < 0.005, "B[{i}] = {}", b[i]);
        }
    }

    fn conservative() -> RotaryParams {
        RotaryParams {
            back_emf_damping: 0.0,
            arm_limit_rad: 1e9,
            ..RotaryParams::printed()
        }
    }

    #[test]
    fn undriven_undamped_furuta_conserves_energy_and_arm_momentum() {
        let p = conservative();
        let mut plant = RotaryPlant::new(p, [0.0, 2.0, 1.0, -3.0]);
        let s0 = plant.state();
        let (e0, m0) = (p.energy_j(&s0), p.arm_momentum(&s0));
        let (mut de, mut dm): (f64, f64) = (0.0, 0.0);
        for _ in 0..10_000 {
            plant.step(0.0, 1e-3);
            let s = plant.state();
            de = de.max((p.energy_j(&s) - e0).abs() / e0);
            dm = dm.max((p.arm_momentum(&s) - m0).abs() / m0.abs());
        }
        eprintln!("Furuta energy drift over 10 s at 1 kHz: {de:.3e}, arm momentum {dm:.3e}");
        assert!(de < 1e-6, "relative energy drift {de}");
        assert!(dm < 1e-6, "relative momentum drift {dm}");
    }

    #[test]
    fn back_emf_brakes_the_arm() {
        let p = RotaryParams::printed();
        let mut plant = RotaryPlant::new(p, [0.0, core::f64::consts::PI, 5.0, 0.0]);
        let mut previous = 5.0;
        for _ in 0..10 {
            for _ in 0..1000 {
                plant.step(0.0, 1e-3);
            }
            let rate = plant.state()[2];
            assert!(rate > 0.0 && rate < previous, "{:?}", plant.state());
            previous = rate;
        }
        // The slow pole (−0.35 /s at upright) sets the pace: about 5·e^(−3.5) after 10 s.
        assert!(previous < 0.25, "{previous}");
    }

    #[test]
    fn voltage_is_saturated() {
        let p = RotaryParams::printed();
        let mut a = RotaryPlant::new(p, [0.0; 4]);
        let mut b = RotaryPlant::new(p, [0.0; 4]);
        for _ in 0..100 {
            a.step(10.0, 1e-3);
            b.step(24.0, 1e-3);
        }
        assert_eq!(a.state(), b.state());
        assert!(a.state()[0] > 0.0);
    }

    #[test]
    fn static_friction_holds_below_breakaway_and_lets_go_above() {
        let p = RotaryParams {
            breakaway_voltage_v: 1.83,
            ..RotaryParams::printed()
        };
        // Pendulum hanging at rest, so only the motor loads the arm.
        let hanging = [0.0, core::f64::consts::PI, 0.0, 0.0];
        let mut held = RotaryPlant::new(p, hanging);
        for _ in 0..1000 {
            held.step(1.80, 1e-3);
        }
        assert_eq!(held.state()[0], 0.0, "1.80 V must not move the arm");
        assert!(held.arm_stuck());
        let mut moving = RotaryPlant::new(p, hanging);
        for _ in 0..1000 {
            moving.step(1.90, 1e-3);
        }
        assert!(
            moving.state()[0] > 0.01,
            "1.90 V must move it: {:?}",
            moving.state()
        );
        // Without friction 1.80 V moves the arm too.
        let mut free = RotaryPlant::new(RotaryParams::printed(), hanging);
        for _ in 0..1000 {
            free.step(1.80, 1e-3);
        }
        assert!(free.state()[0] > 0.1);
    }

    #[test]
    fn static_friction_stops_a_coasting_arm() {
        let p = RotaryParams {
            breakaway_voltage_v: 1.83,
            ..RotaryParams::printed()
        };
        let mut plant = RotaryPlant::new(p, [0.0, core::f64::consts::PI, 3.0, 0.0]);
        for _ in 0..2000 {
            plant.step(0.0, 1e-3);
        }
        assert!(plant.arm_stuck());
        assert_eq!(plant.state()[2], 0.0);
        let theta = plant.state()[0];
        assert!(theta > 0.0);
        for _ in 0..500 {
            plant.step(0.0, 1e-3);
        }
        assert_eq!(plant.state()[0], theta, "a stuck arm stays put");
    }

    #[test]
    fn arm_limit_is_reported() {
        let p = RotaryParams::printed();
        let mut plant = RotaryPlant::new(p, [2.99, core::f64::consts::PI, 2.0, 0.0]);
        let mut reached = false;
        for _ in 0..100 {
            reached |= plant.step(0.0, 1e-3).beyond_limit;
        }
        assert!(reached);
    }

    #[test]
    fn an_unchanged_table_leaves_the_model_bit_for_bit() {
        let table = RotaryPhysical::document_001();
        for spec in [
            RotarySpec::default(),
            RotarySpec {
                model: RotaryModel::Physical,
                breakaway_voltage_v: 1.83,
                ..RotarySpec::default()
            },
        ] {
            let p = spec.params();
            assert_eq!(p.with_physical_change(&table, &table), p);
        }
    }

    #[test]
    fn a_changed_table_moves_the_lumped_numbers() {
        let table = RotaryPhysical::document_001();
        let changed = RotaryPhysical {
            back_emf_v_s_rad: 0.04,
            pendulum_inertia_kg_m2: 2.0e-4,
            pendulum_com_m: 0.16,
            arm_damping_n_m_s_rad: 1e-4,
            ..table
        };
        // The physical model becomes the changed table's, to round-off.
        let physical = RotaryParams::physical().with_physical_change(&table, &changed);
        let want = RotaryParams::from_physical(&changed);
        let close = |x: f64, y: f64| (x - y).abs() <= 1e-12 * y.abs().max(1e-12);
        assert!(close(
            physical.pendulum_inertia_kg_m2,
            want.pendulum_inertia_kg_m2
        ));
        assert!(close(physical.coupling_kg_m2, want.coupling_kg_m2));
        assert!(close(physical.gravity_torque_n_m, want.gravity_torque_n_m));
        assert!(close(physical.back_emf_damping, want.back_emf_damping));
        assert_eq!(physical.arm_damping_n_m_s_rad, 1e-4);
        // The printed model takes the same differences on top of its fit.
        let printed = RotaryParams::printed();
        let moved = printed.with_physical_change(&table, &changed);
        let e = printed.torque_per_volt;
        assert!(close(
            moved.back_emf_damping - printed.back_emf_damping,
            e * (0.04 - 0.03334)
        ));
        let m = table.pendulum_mass_kg;
        assert!(close(
            moved.gravity_torque_n_m - printed.gravity_torque_n_m,
            m * table.gravity_m_s2 * (0.16 - 0.153)
        ));
        assert_eq!(moved.voltage_limit_v, printed.voltage_limit_v);
        assert_eq!(moved.torque_per_volt, printed.torque_per_volt);
    }
}
