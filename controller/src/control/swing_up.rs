//! Energy-based swing-up (Åström & Furuta, "Swinging up a pendulum by energy control", 2000)
//! for both plants, and the hysteresis switch that hands the pendulum to the balancing law.
//!
//! Both mechanisms are written as one pendulum whose energy the actuator changes,
//!
//! ```text
//! E = ½·J(φ)·φ̇² + G·(cos φ − 1),   J(φ) = J₀ − J₁·cos²φ      φ from upright, π hanging
//! Ė = β·φ̇·cos φ·w                                             w: the actuator's acceleration
//! ```
//!
//! so `E` is zero upright at rest and −2·G hanging at rest:
//! - cart (document 000, `l_eq·φ̈ + ẍ·cos φ = g·sin φ`): per unit pendulum mass `J₀ = l·l_eq`,
//!   `J₁ = 0`, `G = g·l`, `β = −l` and `w = ẍ` (l_eq = l for the point mass, 4/3·l for a rod);
//!   the drive's reaction is neglected, as the document does, so `E` is the pendulum's own;
//! - rotary (document 001): the arm is light (`b²/(a·c)` ≈ 0.4), so the pendulum's own energy
//!   swings with the arm's; the conserved quantity to pump is the Furuta's energy less the
//!   arm's free motion, `E = E_total − p_θ²/(2a)` with the arm momentum `p_θ = a·θ̇ − b·cos α·α̇`
//!   (θ is cyclic: `ṗ_θ = τ`, the motor's torque, and `Ė_total = τ·θ̇`). Then `J₀ = c`,
//!   `J₁ = b²/a`, `G = d`, and with `τ = J_r·w`, `J_r = a − b²/c` (so that `w` is θ̈ of the
//!   linear model), `β = b·J_r/a`.
//!
//! The energy law asks for `w = −k_e·ε·σ(β·φ̇·cos φ)`, saturated, with `ε = (E − E_up)/G` the
//! energy error in units of the gravity torque and σ a sign with a narrow linear zone, so that
//! `Ė ≥ 0` while the energy is short of the target and `Ė ≤ 0` beyond it. (A pure sign chatters
//! at small swings once the command acts a sample late: each push reverses φ̇ before the next
//! sample sees it.) At rest at the bottom σ is zero; there the law pushes one way to start. A
//! PD term on the actuator's position keeps the cart on its rail and the arm inside its
//! travel, `w += −k_p·p − k_d·v`, where `v` is the cart's velocity, and for the Furuta arm the
//! free-motion part `p_θ/a` of θ̇ — damping θ̇ itself would damp the swing the arm follows.
//!
//! The acceleration is then turned into the plant's input:
//! - cart: the drive's velocity servo `T·ẍ + ẋ = K·U` is inverted over one sample of
//!   zero-order hold, `U = (v̂ + τ·w)/K` with `τ = h/(1 − e^(−h/T))`: the command after which
//!   the servo's velocity has grown by exactly `w·h` at the end of the sample (`τ → T + h/2`
//!   for `h ≪ T`: the continuous inversion `U = (T·ẍ + ẋ)/K`). `v̂` is the velocity the servo
//!   model predicts from the commands already sent, started from the measured `ẋ` when the
//!   swing-up takes over: with the measured `ẋ` in its place the inversion closes a velocity
//!   loop of gain `K_true/K` that a servo 30 % stronger than nominal makes unstable, while the
//!   prediction leaves a gain error as a scaled acceleration and a velocity bias to the
//!   centring term;
//! - rotary: `V = (J_r·w + f·θ̇)/e`, i.e. `(w − A22·θ̇)/B2` in the linear model's terms (the
//!   back-EMF compensated), plus the arm's static friction as a Coulomb feed-forward when the
//!   model has one.
//!
//! [`SwingUp::should_balance`] and [`SwingUp::update`] decide who drives: the balancing law
//! takes over once `|φ|` is below the catch angle with the energy within a band of the
//! upright's, and hands back only when `|φ|` exceeds a wider release angle (hysteresis). The
//! angle is wrapped to (−π, π] first, so a pendulum that has gone round once is upright again
//! at 2π; the balancing law must be given the wrapped angle too ([`wrap_angle`]).
//!
//! Pure code: no clock, no I/O; the state is an argument.

use core::f64::consts::{PI, TAU};
use core::fmt;

use plant::{CartParams, RotaryParams};

/// The sample period the constructors assume, in s (the catalogue's SYNC period).
pub const DEFAULT_SAMPLE_PERIOD_S: f64 = 0.01;

/// The angle `phi` wrapped to (−π, π]: 0 is upright whatever the number of turns.
///
/// The control step and the swing-up share this one definition, so the balancing law and the
/// energy controller see the same bits for the same angle. `phi` in [0, π] comes back exactly.
pub fn wrap_angle(phi: f64) -> f64 {
    let wrapped = phi.rem_euclid(TAU);
    if wrapped > PI { wrapped - TAU } else { wrapped }
}

/// Energy above the hanging rest, in units of G, below which the pendulum counts as at rest
/// at the bottom and is pushed one way to start (1e−3: a swing of about 2.6°).
pub const START_BAND: f64 = 1e-3;

/// Which controller drives the plant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Mode {
    /// The energy law: pump the pendulum up.
    #[default]
    SwingUp,
    /// The balancing (LQR) law, near upright.
    Balance,
}

/// A swing-up parameter that cannot be used.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SwingUpError {
    /// The sample period is not a finite number > 0 (the value given).
    SamplePeriod(f64),
    /// A gain or limit is negative or not finite (its name and value).
    Gain(&'static str, f64),
    /// The catch angle is not positive or the release angle is not above it (catch, release).
    Hysteresis(f64, f64),
}

impl fmt::Display for SwingUpError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SwingUpError::SamplePeriod(v) => {
                write!(f, "sample period {v} s: must be finite and > 0")
            }
            SwingUpError::Gain(name, v) => write!(f, "{name} = {v}: must be finite and >= 0"),
            SwingUpError::Hysteresis(catch, release) => write!(
                f,
                "catch angle {catch} rad, release angle {release} rad: need 0 < catch < release"
            ),
        }
    }
}

impl std::error::Error for SwingUpError {}

/// The pendulum as the energy law sees it: an energy `E = ½·J(φ)·φ̇² + G·(cos φ − 1)` with
/// `J(φ) = J₀ − J₁·cos²φ`, whose rate under the actuator's acceleration `w` is
/// `Ė = β·φ̇·cos φ·w`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pendulum {
    /// J₀: inertia about the pivot (kg·m², or m² per kg of pendulum for the cart).
    pub inertia: f64,
    /// J₁: the part of the inertia the actuator's free motion takes away at cos²φ = 1
    /// (0 for the cart, whose servo is stiff; b²/a for the Furuta arm).
    pub inertia_cos2: f64,
    /// G: gravity torque at horizontal (N·m, or J/kg for the cart).
    pub gravity_torque: f64,
    /// β: how the actuator's acceleration changes the energy (sign included).
    pub coupling: f64,
}

impl Pendulum {
    /// The energy error `(E − E_up)/G`: 0 upright at rest, −2 hanging at rest.
    pub fn normalised_energy(&self, phi: f64, phi_dot: f64) -> f64 {
        let cos = phi.cos();
        let inertia = self.inertia - self.inertia_cos2 * cos * cos;
        0.5 * inertia / self.gravity_torque * phi_dot * phi_dot + cos - 1.0
    }
}

/// The tuning of the energy law and the centring term.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gains {
    /// k_e: actuator acceleration per unit of normalised energy error (m/s² or rad/s²).
    pub energy_gain: f64,
    /// Saturation of the energy law's acceleration, ± (m/s² or rad/s²).
    pub pump_limit: f64,
    /// Width of the linear zone of the switching sign, in rad/s of `φ̇·cos φ` (0 = a pure
    /// sign). A pure sign chatters at small swings once the command acts a sample late.
    pub sign_width_rad_s: f64,
    /// Energy target above the upright's, in units of G (a margin against friction).
    pub energy_margin: f64,
    /// k_p: centring stiffness, 1/s² (acceleration per unit of position).
    pub centring_stiffness: f64,
    /// k_d: centring damping, 1/s (acceleration per unit of velocity).
    pub centring_damping: f64,
}

impl Gains {
    fn check(&self) -> Result<(), SwingUpError> {
        let fields = [
            ("energy_gain", self.energy_gain),
            ("pump_limit", self.pump_limit),
            ("sign_width_rad_s", self.sign_width_rad_s),
            ("energy_margin", self.energy_margin),
            ("centring_stiffness", self.centring_stiffness),
            ("centring_damping", self.centring_damping),
        ];
        for (name, value) in fields {
            if !value.is_finite() || value < 0.0 {
                return Err(SwingUpError::Gain(name, value));
            }
        }
        Ok(())
    }
}

/// When the balancing law takes over and when it hands back.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Switch {
    /// Take over below this |φ|, in rad.
    pub catch_angle_rad: f64,
    /// ... and only while |(E − E_up)/G| is below this.
    pub catch_energy_band: f64,
    /// Hand back to the swing-up above this |φ|, in rad (> the catch angle).
    pub release_angle_rad: f64,
}

impl Default for Switch {
    fn default() -> Self {
        Switch::DEFAULT
    }
}

impl Switch {
    /// Catch within 20°, energy within 0.2·G (about a 37° swing's worth), release beyond 35°.
    pub const DEFAULT: Switch = Switch {
        catch_angle_rad: 20.0 * PI / 180.0,
        catch_energy_band: 0.2,
        release_angle_rad: 35.0 * PI / 180.0,
    };

    fn check(&self) -> Result<(), SwingUpError> {
        let (catch, release) = (self.catch_angle_rad, self.release_angle_rad);
        if !(catch.is_finite() && release.is_finite() && catch > 0.0 && release > catch) {
            return Err(SwingUpError::Hysteresis(catch, release));
        }
        if !self.catch_energy_band.is_finite() || self.catch_energy_band < 0.0 {
            return Err(SwingUpError::Gain(
                "catch_energy_band",
                self.catch_energy_band,
            ));
        }
        Ok(())
    }
}

/// How the actuator's acceleration becomes the plant's input.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Actuator {
    /// Velocity servo `T·ẍ + ẋ = K·U`, held over samples of `h`.
    Servo {
        time_constant_s: f64,
        gain: f64,
        sample_period_s: f64,
        /// τ = h/(1 − e^(−h/T)).
        effective_lag_s: f64,
    },
    /// DC motor on the Furuta arm.
    Motor {
        /// J_r = a − b²/c: torque per unit of w.
        reduced_inertia: f64,
        /// b/a: how much of θ̇ the pendulum's swing carries, per unit of cos α·α̇.
        momentum_ratio: f64,
        /// e = K_t/R_m.
        torque_per_volt: f64,
        /// f + B_r: back-EMF and viscous damping of the arm.
        damping: f64,
        /// Static friction breakaway voltage (0 = none).
        breakaway_v: f64,
    },
}

impl Actuator {
    fn servo(time_constant_s: f64, gain: f64, sample_period_s: f64) -> Actuator {
        let ratio = sample_period_s / time_constant_s;
        // 1 − e^(−r) loses digits for small r; exp_m1 keeps them.
        let effective_lag_s = sample_period_s / -(-ratio).exp_m1();
        Actuator::Servo {
            time_constant_s,
            gain,
            sample_period_s,
            effective_lag_s,
        }
    }

    /// The servo's velocity one sample after `velocity` with `command` held over the sample.
    fn servo_velocity_after(&self, velocity: f64, command: f64) -> f64 {
        match *self {
            Actuator::Servo {
                time_constant_s,
                gain,
                sample_period_s,
                ..
            } => {
                let target = gain * command;
                target + (velocity - target) * (-sample_period_s / time_constant_s).exp()
            }
            Actuator::Motor { .. } => velocity,
        }
    }

    /// The input that produces the acceleration `accel` at actuator velocity `velocity`.
    fn input(&self, accel: f64, velocity: f64) -> f64 {
        match *self {
            Actuator::Servo {
                gain,
                effective_lag_s,
                ..
            } => (velocity + effective_lag_s * accel) / gain,
            Actuator::Motor {
                reduced_inertia,
                torque_per_volt,
                damping,
                breakaway_v,
                ..
            } => {
                let volts = (reduced_inertia * accel + damping * velocity) / torque_per_volt;
                // Coulomb friction opposes the motion, or the drive while the arm is at rest.
                let direction = if velocity != 0.0 { velocity } else { accel };
                volts + breakaway_v * sign_or_zero(direction)
            }
        }
    }

    /// The velocity the centring term damps: the cart's; for the Furuta arm the free-motion
    /// part of θ̇, `p_θ/a = θ̇ − (b/a)·cos α·α̇`.
    fn centring_velocity(&self, velocity: f64, phi: f64, phi_dot: f64) -> f64 {
        match *self {
            Actuator::Servo { .. } => velocity,
            Actuator::Motor { momentum_ratio, .. } => {
                velocity - momentum_ratio * phi.cos() * phi_dot
            }
        }
    }
}

fn sign_or_zero(v: f64) -> f64 {
    if v > 0.0 {
        1.0
    } else if v < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// Where the four quantities sit in the plant's state vector.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Layout {
    position: usize,
    velocity: usize,
    angle: usize,
    rate: usize,
}

/// Cart `[x, ẋ, φ, φ̇]`.
const CART: Layout = Layout {
    position: 0,
    velocity: 1,
    angle: 2,
    rate: 3,
};
/// Rotary `[θ, α, θ̇, α̇]`.
const ROTARY: Layout = Layout {
    position: 0,
    velocity: 2,
    angle: 1,
    rate: 3,
};

/// What the law computed in its latest [`SwingUp::command`] (telemetry).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Sample {
    /// The energy error `(E − E_up)/G`.
    pub energy: f64,
    /// The energy law's acceleration, after its saturation.
    pub pump: f64,
    /// The centring term's acceleration.
    pub centring: f64,
    /// The command before the input saturation.
    pub unsaturated: f64,
    /// The command sent (saturated).
    pub command: f64,
}

/// The swing-up controller of one plant, with its mode.
#[derive(Debug, Clone, PartialEq)]
pub struct SwingUp {
    layout: Layout,
    pendulum: Pendulum,
    actuator: Actuator,
    gains: Gains,
    switch: Switch,
    command_limit: f64,
    mode: Mode,
    /// The servo velocity the commands sent so far lead to (cart only).
    servo_velocity: Option<f64>,
    last: Option<Sample>,
    invalid_inputs: u64,
}

impl SwingUp {
    /// The cart swing-up for document 000's plant, sampled every [`DEFAULT_SAMPLE_PERIOD_S`].
    ///
    /// The energy law's acceleration is capped at 0.25·g per 0.5 m of `rail_limit_m` (2.45 m/s²
    /// on the default rail: the pendulum is up after about three swings), the centring term
    /// has ω = 2 rad/s, ζ = 0.5; closed-loop on document 000's plant the cart stays
    /// within about 40 % of the rail (figures in `tests/swing_up.rs`).
    pub fn cart(params: &CartParams) -> Self {
        let length = params.length_m;
        let equivalent_length = params.equivalent_length_m();
        let rail_scale = params.rail_limit_m / 0.5;
        let pump_limit = 0.25 * params.gravity_m_s2 * rail_scale;
        SwingUp {
            layout: CART,
            pendulum: Pendulum {
                inertia: length * equivalent_length,
                inertia_cos2: 0.0,
                gravity_torque: params.gravity_m_s2 * length,
                coupling: -length,
            },
            actuator: Actuator::servo(
                params.servo_time_constant_s,
                params.servo_gain,
                DEFAULT_SAMPLE_PERIOD_S,
            ),
            gains: Gains {
                energy_gain: 10.0 * pump_limit,
                pump_limit,
                sign_width_rad_s: 1.0,
                energy_margin: 0.0,
                centring_stiffness: 4.0,
                centring_damping: 2.0,
            },
            switch: Switch::DEFAULT,
            command_limit: params.command_limit,
            mode: Mode::SwingUp,
            servo_velocity: None,
            last: None,
            invalid_inputs: 0,
        }
    }

    /// The rotary (Furuta) swing-up for document 001's plant in the lumped parameters of the
    /// emulator's model (`RotaryParams::printed()` is the model of record).
    ///
    /// The voltage limit and the arm's static friction are taken from `params`. The energy
    /// law's arm acceleration is capped at 30 rad/s² (about 1.7 V), the centring term has
    /// ω = 2.8 rad/s, ζ = 0.7; closed-loop on the printed model the arm stays within about
    /// half of document 001's ±3 rad (figures in `tests/swing_up.rs`).
    pub fn rotary(params: &RotaryParams) -> Self {
        let pump_limit = 30.0;
        let (a, b, c) = (
            params.arm_inertia_kg_m2,
            params.coupling_kg_m2,
            params.pendulum_inertia_kg_m2,
        );
        let reduced_arm_inertia = a - b * b / c;
        SwingUp {
            layout: ROTARY,
            pendulum: Pendulum {
                inertia: c,
                inertia_cos2: b * b / a,
                gravity_torque: params.gravity_torque_n_m,
                coupling: b / a * reduced_arm_inertia,
            },
            actuator: Actuator::Motor {
                reduced_inertia: reduced_arm_inertia,
                momentum_ratio: b / a,
                torque_per_volt: params.torque_per_volt,
                damping: params.back_emf_damping + params.arm_damping_n_m_s_rad,
                breakaway_v: params.breakaway_voltage_v,
            },
            gains: Gains {
                energy_gain: 10.0 * pump_limit,
                pump_limit,
                sign_width_rad_s: 1.0,
                energy_margin: 0.0,
                centring_stiffness: 8.0,
                centring_damping: 4.0,
            },
            switch: Switch::DEFAULT,
            command_limit: params.voltage_limit_v,
            mode: Mode::SwingUp,
            servo_velocity: None,
            last: None,
            invalid_inputs: 0,
        }
    }

    /// The same controller for another sample period (cart only: the servo inversion holds the
    /// command over one sample; the rotary inversion does not depend on it).
    ///
    /// # Errors
    /// [`SwingUpError::SamplePeriod`] unless `sample_period_s` is finite and > 0.
    pub fn with_sample_period_s(mut self, sample_period_s: f64) -> Result<Self, SwingUpError> {
        if !sample_period_s.is_finite() || sample_period_s <= 0.0 {
            return Err(SwingUpError::SamplePeriod(sample_period_s));
        }
        if let Actuator::Servo {
            time_constant_s,
            gain,
            ..
        } = self.actuator
        {
            self.actuator = Actuator::servo(time_constant_s, gain, sample_period_s);
        }
        Ok(self)
    }

    /// The same controller with other gains.
    ///
    /// # Errors
    /// [`SwingUpError::Gain`] naming the first negative or non-finite field.
    pub fn with_gains(mut self, gains: Gains) -> Result<Self, SwingUpError> {
        gains.check()?;
        self.gains = gains;
        Ok(self)
    }

    /// The same controller with other switching thresholds.
    ///
    /// # Errors
    /// [`SwingUpError::Hysteresis`] unless 0 < catch < release; [`SwingUpError::Gain`] for a
    /// negative or non-finite energy band.
    pub fn with_switch(mut self, switch: Switch) -> Result<Self, SwingUpError> {
        switch.check()?;
        self.switch = switch;
        Ok(self)
    }

    /// The gains in use.
    pub fn gains(&self) -> &Gains {
        &self.gains
    }

    /// The switching thresholds in use.
    pub fn switch(&self) -> &Switch {
        &self.switch
    }

    /// The pendulum model the energy law uses.
    pub fn pendulum(&self) -> &Pendulum {
        &self.pendulum
    }

    /// The input saturation, ± (V or volt-equivalent).
    pub fn command_limit(&self) -> f64 {
        self.command_limit
    }

    /// The current mode (as last set by [`SwingUp::update`]).
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// Force the mode (e.g. [`Mode::Balance`] when the loop starts near upright).
    pub fn set_mode(&mut self, mode: Mode) {
        self.mode = mode;
        self.servo_velocity = None;
    }

    /// Back to swing-up with no memory of earlier commands.
    pub fn reset(&mut self) {
        self.set_mode(Mode::SwingUp);
        self.last = None;
    }

    /// The latest command's internals, if a command was computed.
    pub fn last_sample(&self) -> Option<&Sample> {
        self.last.as_ref()
    }

    /// State vectors refused so far (too short or not finite).
    pub fn invalid_inputs(&self) -> u64 {
        self.invalid_inputs
    }

    /// The energy error `(E − E_up)/G` of a state (plant order), if the state is usable.
    pub fn energy(&self, x: &[f64]) -> Option<f64> {
        let (_, _, phi, phi_dot) = self.read(x)?;
        Some(self.pendulum.normalised_energy(phi, phi_dot))
    }

    /// Whether the balancing law should drive in state `x`, given the current mode.
    ///
    /// From swing-up: |φ| below the catch angle and the energy within the band. From balance:
    /// until |φ| passes the release angle. A state that is too short or not finite answers
    /// `false` (the swing-up law then commands 0).
    pub fn should_balance(&self, x: &[f64]) -> bool {
        let Some((_, _, phi, phi_dot)) = self.read(x) else {
            return false;
        };
        let angle = phi.abs();
        match self.mode {
            Mode::Balance => angle <= self.switch.release_angle_rad,
            Mode::SwingUp => {
                angle < self.switch.catch_angle_rad
                    && self.pendulum.normalised_energy(phi, phi_dot).abs()
                        < self.switch.catch_energy_band
            }
        }
    }

    /// Apply the hysteresis to state `x` and return the mode that drives this sample.
    ///
    /// Entering balance forgets the servo velocity the swing-up law predicts: the balancing
    /// law's commands are not its own, so it starts again from the measurement on hand-back.
    pub fn update(&mut self, x: &[f64]) -> Mode {
        self.mode = if self.should_balance(x) {
            Mode::Balance
        } else {
            Mode::SwingUp
        };
        if self.mode == Mode::Balance {
            self.servo_velocity = None;
        }
        self.mode
    }

    /// The swing-up command for state `x` (plant order: cart `[x, ẋ, φ, φ̇]`, rotary
    /// `[θ, α, θ̇, α̇]`), saturated to ± the command limit.
    ///
    /// A state that is too short or not finite is counted and answered with 0.
    pub fn command(&mut self, x: &[f64]) -> f64 {
        let Some((position, velocity, phi, phi_dot)) = self.read(x) else {
            self.invalid_inputs += 1;
            self.last = None;
            return 0.0;
        };
        let g = &self.gains;
        let energy = self.pendulum.normalised_energy(phi, phi_dot);
        let error = energy - g.energy_margin;
        let drive = self.pendulum.coupling.signum() * phi_dot * phi.cos();
        let direction = if energy < START_BAND - 2.0 {
            // At rest at the bottom the switching function is zero: push one way to start.
            1.0
        } else if g.sign_width_rad_s > 0.0 {
            (drive / g.sign_width_rad_s).clamp(-1.0, 1.0)
        } else if drive < 0.0 {
            -1.0
        } else {
            1.0
        };
        let pump = (-g.energy_gain * error * direction).clamp(-g.pump_limit, g.pump_limit);
        let centring = -g.centring_stiffness * position
            - g.centring_damping * self.actuator.centring_velocity(velocity, phi, phi_dot);
        // The servo is inverted about the velocity its model predicts from the commands sent
        // (started from the measurement): inverting about the measured velocity would close a
        // velocity loop of gain K_true/K, unstable for a servo only slightly stronger than
        // its nominal gain.
        let servo = matches!(self.actuator, Actuator::Servo { .. });
        let inversion_velocity = if servo {
            *self.servo_velocity.get_or_insert(velocity)
        } else {
            velocity
        };
        let unsaturated = self.actuator.input(pump + centring, inversion_velocity);
        let command = if unsaturated.is_finite() {
            unsaturated.clamp(-self.command_limit, self.command_limit)
        } else {
            0.0
        };
        if servo {
            self.servo_velocity = Some(
                self.actuator
                    .servo_velocity_after(inversion_velocity, command),
            );
        }
        self.last = Some(Sample {
            energy,
            pump,
            centring,
            unsaturated,
            command,
        });
        command
    }

    /// (position, velocity, wrapped angle, angular rate) of a usable state.
    fn read(&self, x: &[f64]) -> Option<(f64, f64, f64, f64)> {
        let l = self.layout;
        let get = |i: usize| x.get(i).copied().filter(|v| v.is_finite());
        Some((
            get(l.position)?,
            get(l.velocity)?,
            wrap_angle(get(l.angle)?),
            get(l.rate)?,
        ))
    }
}

#[cfg(test)]
mod test {
    use super::*;
    use plant::{CartPlant, State};

    fn cart() -> SwingUp {
        SwingUp::cart(&CartParams::document_000())
    }

    fn rotary() -> SwingUp {
        SwingUp::rotary(&RotaryParams::printed())
    }

    /// A few states spread over the circle, with both signs of every rate.
    fn states() -> Vec<State> {
        let mut out = Vec::new();
        for phi in [0.3, 1.2, 2.0, 2.9, 3.5, 4.4, 5.8] {
            for rate in [-4.0, -0.7, 0.9, 3.0] {
                out.push([0.12, -0.4, phi, rate]);
            }
        }
        out
    }

    #[test]
    fn wrap_angle_maps_to_minus_pi_exclusive_pi_inclusive() {
        let cases = [
            (0.0, 0.0),
            (2.0 * PI, 0.0),
            (-2.0 * PI, 0.0),
            (PI, PI),
            (-PI, PI),
            (3.0 * PI, PI),
            (1.5 * PI, -0.5 * PI),
            (-7.0, 2.0 * PI - 7.0),
            (0.25, 0.25),
        ];
        for (phi, wrapped) in cases {
            let got = wrap_angle(phi);
            assert!((got - wrapped).abs() < 1e-12, "{phi}: {got} vs {wrapped}");
        }
        for phi in [0.0, 1e-300, 0.25, 3.0, PI] {
            assert_eq!(
                wrap_angle(phi).to_bits(),
                phi.to_bits(),
                "{phi} must come back exactly"
            );
        }
    }

    #[test]
    fn energy_is_zero_upright_and_minus_two_hanging() {
        for swing in [cart(), rotary()] {
            let p = swing.pendulum();
            assert_eq!(p.normalised_energy(0.0, 0.0), 0.0);
            assert!((p.normalised_energy(PI, 0.0) + 2.0).abs() < 1e-15);
            assert!((p.normalised_energy(-PI, 0.0) + 2.0).abs() < 1e-15);
        }
        // Cart: the point mass's ½·l²·φ̇² + g·l·(cos φ − 1) over g·l.
        let e = cart().pendulum().normalised_energy(PI, 2.0);
        let (l, g) = (0.225, 9.81);
        assert!((e - (0.5 * l * 2.0 * 2.0 / g - 2.0)).abs() < 1e-12, "{e}");
    }

    #[test]
    fn cart_energy_rate_is_beta_phi_dot_cos_phi_times_the_cart_acceleration() {
        let params = CartParams::document_000();
        let swing = cart();
        let p = swing.pendulum();
        for s in states() {
            for u in [-0.8, 0.0, 0.5] {
                let d = params.derivative(&s, u);
                let h = 1e-6;
                let ahead = |k: f64| {
                    p.normalised_energy(s[2] + k * h * d[2], s[3] + k * h * d[3]) * p.gravity_torque
                };
                let rate = (ahead(1.0) - ahead(-1.0)) / (2.0 * h);
                let predicted = p.coupling * s[3] * s[2].cos() * d[1];
                assert!(
                    (rate - predicted).abs() < 1e-6 * predicted.abs().max(1.0),
                    "{s:?}, u {u}: {rate} vs {predicted}"
                );
            }
        }
    }

    #[test]
    fn rotary_energy_is_the_furuta_energy_less_the_arm_free_motion() {
        let params = RotaryParams::printed();
        let p = *rotary().pendulum();
        let a = params.arm_inertia_kg_m2;
        for s in states() {
            let rotary_state = [0.1, s[2], s[1] * 5.0, s[3]];
            let momentum = params.arm_momentum(&rotary_state);
            // The emulator's energy is zero hanging at rest; ours is zero upright at rest.
            let expected = (params.energy_j(&rotary_state)
                - momentum * momentum / (2.0 * a)
                - 2.0 * params.gravity_torque_n_m)
                / params.gravity_torque_n_m;
            let got = p.normalised_energy(rotary_state[1], rotary_state[3]);
            assert!(
                (got - expected).abs() < 1e-9,
                "{rotary_state:?}: {got} vs {expected}"
            );
        }
    }

    #[test]
    fn rotary_energy_rate_is_beta_phi_dot_cos_phi_times_w() {
        // With the voltage of w = (e·V − f·θ̇)/J_r, the emulator's equations give Ė = β·α̇·cos α·w.
        let params = RotaryParams::printed();
        let swing = rotary();
        let p = swing.pendulum();
        let reduced = params.arm_inertia_kg_m2
            - params.coupling_kg_m2.powi(2) / params.pendulum_inertia_kg_m2;
        for s in states() {
            let x = [0.2, s[2], -1.5, s[3]];
            for volts in [-3.0, 0.0, 2.0] {
                let d = params.derivative(&x, volts);
                let h = 1e-6;
                let energy = |k: f64| {
                    let y: Vec<f64> = (0..4).map(|i| x[i] + k * h * d[i]).collect();
                    swing.energy(&y).unwrap_or(f64::NAN) * p.gravity_torque
                };
                let rate = (energy(1.0) - energy(-1.0)) / (2.0 * h);
                let w = (params.torque_per_volt * volts - params.back_emf_damping * x[2]) / reduced;
                let predicted = p.coupling * x[3] * x[1].cos() * w;
                assert!(
                    (rate - predicted).abs() < 1e-6 * predicted.abs().max(1e-3),
                    "{x:?}, {volts} V: {rate} vs {predicted}"
                );
            }
        }
    }

    #[test]
    fn servo_inversion_gives_the_asked_acceleration_over_one_held_sample() {
        let unlimited = CartParams {
            velocity_limit_m_s: 1e9,
            acceleration_limit_m_s2: 1e9,
            ..CartParams::document_000()
        };
        for s in states() {
            let mut swing = cart();
            let u = swing.command(&s);
            let sample = *swing.last_sample().unwrap_or(&Sample::default());
            assert_eq!(u, sample.unsaturated, "no saturation in these states");
            let mut plant = CartPlant::new(unlimited, s);
            for _ in 0..100 {
                plant.step(u, DEFAULT_SAMPLE_PERIOD_S / 100.0);
            }
            let achieved = (plant.state()[1] - s[1]) / DEFAULT_SAMPLE_PERIOD_S;
            let asked = sample.pump + sample.centring;
            assert!(
                (achieved - asked).abs() < 1e-9,
                "{s:?}: {achieved} vs {asked}"
            );
        }
    }

    #[test]
    fn servo_inversion_follows_its_own_prediction_not_the_measured_velocity() {
        let mut swing = cart();
        let s = [0.0, 0.3, 2.0, 1.0];
        let first = swing.command(&s);
        // A measurement that disagrees with the prediction changes only the centring term.
        let mut moved = s;
        moved[1] = 0.8;
        let second = swing.command(&moved);
        let sample = *swing.last_sample().unwrap_or(&Sample::default());
        let predicted = 0.3 + (first - 0.3) * (1.0 - (-1.0f64).exp());
        let expected = predicted + 0.01 / (1.0 - (-1.0f64).exp()) * (sample.pump + sample.centring);
        assert!((second - expected).abs() < 1e-12, "{second} vs {expected}");
        // Entering balance forgets it: the next swing-up command starts from the measurement.
        swing.set_mode(Mode::Balance);
        swing.set_mode(Mode::SwingUp);
        let fresh = swing.command(&moved);
        let sample = *swing.last_sample().unwrap_or(&Sample::default());
        let expected = 0.8 + 0.01 / (1.0 - (-1.0f64).exp()) * (sample.pump + sample.centring);
        assert!((fresh - expected).abs() < 1e-12, "{fresh} vs {expected}");
    }

    #[test]
    fn rotary_inversion_is_the_printed_b2_at_upright() {
        // At upright and rest the energy law is idle; the centring term −k_p·θ alone asks for
        // θ̈, and V = θ̈/B2 with document 001's B2 = 17.19.
        let mut swing = rotary();
        let theta = 0.5;
        let v = swing.command(&[theta, 0.0, 0.0, 0.0]);
        let wanted = -swing.gains().centring_stiffness * theta;
        assert!((v * 17.19 - wanted).abs() < 1e-3 * wanted.abs(), "{v} V");
        // The back-EMF is compensated with the printed A22 = −0.573: V = (θ̈ − A22·θ̇)/B2.
        let v = swing.command(&[0.0, 0.0, 2.0, 0.0]);
        let wanted = -swing.gains().centring_damping * 2.0 + 0.573 * 2.0;
        assert!((v * 17.19 - wanted).abs() < 2e-3 * wanted.abs(), "{v} V");
    }

    #[test]
    fn static_friction_is_fed_forward_against_the_motion() {
        let params = RotaryParams {
            breakaway_voltage_v: 1.83,
            ..RotaryParams::printed()
        };
        let mut with = SwingUp::rotary(&params);
        let mut without = rotary();
        for (x, sign) in [([0.0, 2.0, 1.0, 0.5], 1.0), ([0.0, 2.0, -1.0, 0.5], -1.0)] {
            let difference = with.command(&x) - without.command(&x);
            assert!((difference - sign * 1.83).abs() < 1e-12, "{difference}");
        }
    }

    #[test]
    fn pump_adds_energy_below_the_target_and_removes_it_above() {
        for mut swing in [cart(), rotary()] {
            let p = *swing.pendulum();
            for s in states() {
                let x = match swing.layout {
                    CART => s,
                    _ => [s[0], s[2], s[1], s[3]],
                };
                swing.command(&x);
                let sample = *swing.last_sample().unwrap_or(&Sample::default());
                let rate = p.coupling * s[3] * s[2].cos() * sample.pump;
                let energy = p.normalised_energy(s[2], s[3]);
                assert!(rate * energy <= 0.0, "{x:?}: ε {energy}, Ė {rate}");
            }
        }
    }

    #[test]
    fn at_rest_at_the_bottom_the_law_pushes_to_start() {
        let mut swing = cart();
        let u = swing.command(&[0.0, 0.0, PI, 0.0]);
        let pump = swing.gains().pump_limit;
        let tau = 0.01 / (1.0 - (-1.0f64).exp());
        assert!((u - tau * pump).abs() < 1e-12, "{u}");
        let mut swing = rotary();
        assert!(swing.command(&[0.0, PI, 0.0, 0.0]) > 0.0);
    }

    #[test]
    fn switch_has_hysteresis_and_needs_the_energy_near_upright() {
        let mut swing = cart();
        let deg = |d: f64| d.to_radians();
        // The state at angle φ with the rate that puts the energy exactly at the upright's.
        let on_target = |phi: f64| {
            let p = cart().pendulum;
            let rate = (2.0 * p.gravity_torque * (1.0 - phi.cos()) / p.inertia).sqrt();
            [0.0, 0.0, phi, -rate]
        };
        assert!(
            !swing.should_balance(&on_target(deg(25.0))),
            "outside the catch angle"
        );
        assert!(swing.should_balance(&on_target(deg(15.0))));
        assert!(
            !swing.should_balance(&[0.0, 0.0, deg(15.0), 8.0]),
            "too much energy to catch"
        );
        // At rest at 15° the energy error is cos 15° − 1 = −0.034: within the band.
        assert!(swing.should_balance(&[0.0, 0.0, deg(15.0), 0.0]));
        assert_eq!(swing.update(&on_target(deg(15.0))), Mode::Balance);
        // Once balancing, 30° still balances, 2π + 10° is upright too, 40° hands back.
        assert_eq!(swing.update(&[0.0, 0.0, deg(30.0), 0.0]), Mode::Balance);
        assert_eq!(
            swing.update(&[0.0, 0.0, 2.0 * PI + deg(10.0), 0.0]),
            Mode::Balance
        );
        assert_eq!(swing.update(&[0.0, 0.0, deg(-40.0), 0.0]), Mode::SwingUp);
        assert_eq!(swing.update(&[0.0, 0.0, deg(30.0), 0.0]), Mode::SwingUp);
        assert_eq!(swing.mode(), Mode::SwingUp);
    }

    #[test]
    fn bad_states_are_counted_and_answered_with_zero() {
        let mut swing = cart();
        for bad in [
            &[0.0, 0.0, 1.0][..],
            &[],
            &[f64::NAN, 0.0, 1.0, 0.0],
            &[0.0, f64::INFINITY, 1.0, 0.0],
            &[0.0, 0.0, f64::NAN, 0.0],
        ] {
            assert_eq!(swing.command(bad), 0.0);
            assert!(!swing.should_balance(bad));
            assert_eq!(swing.energy(bad), None);
        }
        assert_eq!(swing.invalid_inputs(), 5);
        assert_eq!(swing.last_sample(), None);
        // Longer slices are fine: the plant's four states come first.
        assert!(swing.command(&[0.0, 0.0, 2.0, 1.0, 99.0]).is_finite());
    }

    #[test]
    fn commands_stay_within_the_limit() {
        for mut swing in [cart(), rotary()] {
            let limit = swing.command_limit();
            for s in states() {
                for scale in [1.0, 100.0, 1e6] {
                    let x = [s[0] * scale, s[1] * scale, s[2], s[3] * scale];
                    let u = swing.command(&x);
                    assert!(u.abs() <= limit, "{x:?}: {u}");
                }
            }
        }
    }

    #[test]
    fn invalid_tuning_is_refused_with_the_value_named() {
        let gains = Gains {
            pump_limit: -1.0,
            ..*cart().gains()
        };
        let error = cart().with_gains(gains).err();
        assert_eq!(error, Some(SwingUpError::Gain("pump_limit", -1.0)));
        assert_eq!(
            error.map(|e| e.to_string()).unwrap_or_default(),
            "pump_limit = -1: must be finite and >= 0"
        );
        let switch = Switch {
            release_angle_rad: 0.1,
            ..Switch::DEFAULT
        };
        assert!(matches!(
            cart().with_switch(switch),
            Err(SwingUpError::Hysteresis(_, _))
        ));
        assert_eq!(
            cart().with_sample_period_s(0.0).err(),
            Some(SwingUpError::SamplePeriod(0.0))
        );
        assert!(cart().with_sample_period_s(0.005).is_ok());
    }
}
