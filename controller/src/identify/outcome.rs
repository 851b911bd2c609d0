//! What an identification means for the configuration (pure): the experiment a configuration
//! asks for, each identified value beside the configured one, and the configuration with the
//! identified values in place.
//!
//! Never reads or writes a file: `controller identify` does that with what this returns.

use std::f64::consts::TAU;

use rig::{Config, PlantKind};

use super::analysis::Identified;
use super::experiment::ExperimentSpec;
use super::fit::{self, Estimate};

/// How many standard deviations apart an identified and a configured value must be to be
/// marked as differing.
pub const DIFFERS_SIGMAS: f64 = 3.0;

/// The experiment `config` asks for: the plant's defaults, then the `[identify]` table.
pub fn experiment_spec(config: &Config) -> ExperimentSpec {
    let ts = config.timing.sample_period_s;
    let mut spec = match config.plant.kind {
        PlantKind::Cart => {
            let c = &config.plant.cart;
            ExperimentSpec::cart(ts, c.servo_gain, c.length_m, c.gravity_m_s2)
        }
        PlantKind::Rotary => {
            let model = Rotary::model(config);
            ExperimentSpec::rotary(ts, model.gain_rad_s_v, model.swing_hz)
        }
    };
    let i = &config.identify;
    spec.travel = i.travel.unwrap_or(spec.travel);
    spec.pulse = i.pulse.unwrap_or(spec.pulse);
    spec.hold_per_s = i.hold_per_s.unwrap_or(spec.hold_per_s);
    spec.excitation = i.excitation.unwrap_or(spec.excitation);
    spec.swing_s = i.swing_s.unwrap_or(spec.swing_s);
    spec.command_limit = i.command_limit.unwrap_or(spec.command_limit);
    spec
}

/// The configuration the experiment runs with: `config` with the pendulum hanging at rest
/// (the encoders preset to 180°), no balancing scenario, no swing-up.
pub fn experiment_config(config: &Config) -> Config {
    let mut run = config.clone();
    run.scenario.initial_angle_deg = 180.0;
    run.scenario.steps.clear();
    run.scenario.kicks.clear();
    run.controller.swing_up = false;
    run
}

/// What the model of the rotary plant says about what identification measures.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Rotary {
    /// Steady-state arm velocity per volt, G = e/(f + B_r), in rad/s/V.
    gain_rad_s_v: f64,
    /// The arm's time constant a/(f + B_r), in s.
    time_constant_s: f64,
    /// Back-EMF constant K_m = f/e, in V·s/rad.
    back_emf_v_s_rad: f64,
    /// Natural frequency of the hanging pendulum with the arm held, √(d/c)/2π, in Hz.
    swing_hz: f64,
    /// J_p of the physical table, in kg·m².
    pendulum_inertia_kg_m2: f64,
}

impl Rotary {
    fn model(config: &Config) -> Rotary {
        let p = config.plant.rotary.params();
        let damping = p.back_emf_damping + p.arm_damping_n_m_s_rad;
        Rotary {
            gain_rad_s_v: p.torque_per_volt / damping,
            time_constant_s: p.arm_inertia_kg_m2 / damping,
            back_emf_v_s_rad: p.back_emf_damping / p.torque_per_volt,
            swing_hz: (p.gravity_torque_n_m / p.pendulum_inertia_kg_m2).sqrt() / TAU,
            pendulum_inertia_kg_m2: config.plant.rotary.physical().pendulum_inertia_kg_m2,
        }
    }
}

/// One identified quantity beside the configured one.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Finding {
    /// The configuration key it goes to, or a name when no key holds it.
    pub key: String,
    /// Unit, for the summary.
    pub unit: &'static str,
    /// What the configuration said (`None`: nothing to compare with).
    pub configured: Option<f64>,
    pub identified: Estimate,
    /// Whether the two lie more than [`DIFFERS_SIGMAS`] σ apart.
    pub differs: bool,
    /// Whether the identified value was written into the configuration.
    pub written: bool,
}

impl Finding {
    fn new(key: &str, unit: &'static str, configured: Option<f64>, identified: Estimate) -> Self {
        Finding {
            key: key.to_owned(),
            unit,
            configured,
            identified,
            differs: configured.is_some_and(|c| identified.differs_from(c, DIFFERS_SIGMAS)),
            written: false,
        }
    }

    fn written(mut self) -> Self {
        self.written = true;
        self
    }
}

/// Everything identification concluded about a configuration.
#[derive(Debug, Clone)]
pub struct Conclusion {
    /// Each value, configured and identified.
    pub findings: Vec<Finding>,
    /// The configuration with the identified values in place.
    pub config: Config,
    /// What the record cannot tell, said in the report.
    pub notes: Vec<String>,
}

/// A sign as a value without uncertainty.
fn exact(value: f64) -> Estimate {
    Estimate { value, sigma: 0.0 }
}

/// The configured scale with the identified sign.
fn signed(configured: f64, sign: f64) -> f64 {
    sign * configured.abs()
}

/// The quotient of two estimates, its σ to first order.
fn ratio(num: Estimate, den: Estimate) -> Estimate {
    let value = num.value / den.value;
    let relative = ((num.sigma / num.value).powi(2) + (den.sigma / den.value).powi(2)).sqrt();
    Estimate {
        value,
        sigma: (value * relative).abs(),
    }
}

/// Compare `id` with `config` (the configuration the experiment ran from) and put the
/// identified values in its place.
pub fn conclude(config: &Config, id: &Identified) -> Conclusion {
    let mut out = config.clone();
    let c = &config.controller;
    let mut findings = vec![
        Finding::new(
            "controller.position_sign",
            "",
            Some(c.position_sign.signum()),
            exact(id.position_sign),
        )
        .written(),
        Finding::new(
            "controller.angle_sign",
            "",
            Some(c.angle_sign.signum()),
            exact(id.angle_sign),
        )
        .written(),
    ];
    out.controller.position_sign = signed(c.position_sign, id.position_sign);
    out.controller.angle_sign = signed(c.angle_sign, id.angle_sign);
    let servo = &id.servo;
    let mut notes = Vec::new();
    match config.plant.kind {
        PlantKind::Cart => {
            let model = &config.plant.cart;
            // The fitted bias is a velocity at the cart; the drive adds it to its demand, which
            // the command reaches through the model's gain (command_per_u).
            let demand_per_u = match config.drive.mode {
                rig::DriveMode::Voltage => 1.0,
                _ => model.servo_gain,
            };
            let demand_bias = ratio(servo.bias, servo.gain);
            let demand_bias = Estimate {
                value: demand_bias.value * demand_per_u,
                sigma: demand_bias.sigma * demand_per_u,
            };
            findings.extend([
                Finding::new(
                    "plant.cart.servo_time_constant_s",
                    "s",
                    Some(model.servo_time_constant_s),
                    servo.time_constant_s,
                )
                .written(),
                Finding::new(
                    "plant.cart.servo_gain",
                    "m/s per u",
                    Some(model.servo_gain),
                    servo.gain,
                )
                .written(),
                Finding::new(
                    "controller.velocity_bias_m_s",
                    "m/s",
                    Some(c.velocity_bias_m_s),
                    demand_bias,
                )
                .written(),
                Finding::new(
                    "plant.cart.length_m",
                    "m",
                    Some(model.length_m),
                    id.length_m,
                )
                .written(),
                Finding::new(
                    "plant.cart.pivot_friction_per_s",
                    "1/s",
                    Some(model.pivot_friction_per_s),
                    id.pivot_friction_per_s,
                )
                .written(),
                Finding::new("servo dead time", "s", None, servo.dead_time_s),
                Finding::new(
                    "pendulum natural frequency",
                    "Hz",
                    Some(model.gravity_m_s2.sqrt() / model.length_m.sqrt() / TAU),
                    id.swing.natural_frequency_hz,
                ),
            ]);
            let cart = &mut out.plant.cart;
            cart.servo_time_constant_s = servo.time_constant_s.value;
            cart.servo_gain = servo.gain.value;
            cart.length_m = id.length_m.value;
            cart.pivot_friction_per_s = id.pivot_friction_per_s.value.max(0.0);
            // The offset is cancelled through the new model's gain: −b/K of it per command.
            out.controller.velocity_bias_m_s = demand_bias.value;
        }
        PlantKind::Rotary => {
            let model = Rotary::model(config);
            let physical = config.plant.rotary.physical();
            let back_emf = ratio(exact(1.0), servo.gain);
            let inertia = fit::pendulum_inertia_kg_m2(
                id.swing.natural_frequency_hz,
                physical.pendulum_mass_kg,
                physical.gravity_m_s2,
                physical.pendulum_com_m,
            );
            findings.extend([
                Finding::new(
                    "motor back-EMF constant K_m",
                    "V·s/rad",
                    Some(model.back_emf_v_s_rad),
                    back_emf,
                ),
                Finding::new(
                    "arm velocity per volt G",
                    "rad/s/V",
                    Some(model.gain_rad_s_v),
                    servo.gain,
                ),
                Finding::new(
                    "arm time constant",
                    "s",
                    Some(model.time_constant_s),
                    servo.time_constant_s,
                ),
                Finding::new("arm voltage offset", "rad/s", None, servo.bias),
                Finding::new("drive dead time", "s", None, servo.dead_time_s),
                Finding::new(
                    "pendulum natural frequency",
                    "Hz",
                    Some(model.swing_hz),
                    id.swing.natural_frequency_hz,
                ),
                Finding::new(
                    "pendulum inertia J_p",
                    "kg·m²",
                    Some(model.pendulum_inertia_kg_m2),
                    inertia,
                ),
            ]);
            notes.push(
                "K_m = 1/G with the arm's viscous damping B_r taken as 0 (document 001's \
                 assumption): from voltage and arm angle alone back-EMF and viscous damping \
                 cannot be told apart, only their sum."
                    .to_owned(),
            );
            notes.push(
                "J_p = M_p·g·l_p/(4π²f²) (document 001's method) is the inertia about the pivot; \
                 the rotary model takes its constants from document 001's table, so no key \
                 holds these values and they are reported only."
                    .to_owned(),
            );
        }
    }
    Conclusion {
        findings,
        config: out,
        notes,
    }
}

#[cfg(test)]
mod test {
    use super::*;
    use crate::identify::fit::{ServoFit, SwingFit};

    fn identified(position_sign: f64, gain: f64, bias: f64) -> Identified {
        let e = |value: f64, sigma: f64| Estimate { value, sigma };
        Identified {
            position_sign,
            angle_sign: 1.0,
            servo: ServoFit {
                time_constant_s: e(0.025, 0.0002),
                gain: e(gain, 0.002),
                bias: e(bias, 0.0002),
                dead_time_s: e(0.01, 0.0001),
                residual_rms: 1e-5,
                samples: 480,
            },
            swing: SwingFit {
                damped_frequency_hz: e(0.91, 0.001),
                decay_per_s: e(0.025, 0.001),
                natural_frequency_hz: e(0.91, 0.001),
                amplitude_rad: 0.1,
                rms_amplitude_rad: 0.05,
                centre_rad: std::f64::consts::PI,
                residual_rms: 1e-4,
                samples: 800,
            },
            length_m: e(0.30, 0.001),
            pivot_friction_per_s: e(0.05, 0.002),
        }
    }

    #[test]
    fn the_cart_gets_the_identified_values_and_the_demand_offset() {
        let config = Config::default();
        let c = conclude(&config, &identified(-1.0, 0.8, 0.016));
        let cart = &c.config.plant.cart;
        assert_eq!(cart.servo_gain, 0.8);
        assert_eq!(cart.servo_time_constant_s, 0.025);
        assert_eq!(cart.length_m, 0.30);
        assert_eq!(c.config.controller.position_sign, -1.0);
        assert_eq!(c.config.controller.angle_sign, 1.0);
        // 0.016 m/s at the cart through a servo of gain 0.8 per u, u reaching the drive as
        // 1.0 m/s per u: a demand offset of 0.02 m/s.
        assert!((c.config.controller.velocity_bias_m_s - 0.02).abs() < 1e-12);
        let differs: Vec<_> = c
            .findings
            .iter()
            .filter(|f| f.differs)
            .map(|f| f.key.as_str())
            .collect();
        assert!(differs.contains(&"controller.position_sign"), "{differs:?}");
        assert!(differs.contains(&"plant.cart.servo_gain"), "{differs:?}");
        assert!(!differs.contains(&"controller.angle_sign"), "{differs:?}");
        // The written file is a whole configuration.
        let text = c.config.to_toml_string();
        assert_eq!(Config::from_toml_str(&text).unwrap(), c.config);
    }

    #[test]
    fn the_spec_takes_the_identify_table_over_the_plant_defaults() {
        let mut config = Config::default();
        config.identify.travel = Some(0.03);
        let spec = experiment_spec(&config);
        assert_eq!(spec.travel, 0.03);
        assert_eq!(spec.pulse, 0.08);
        let hanging = experiment_config(&config);
        assert_eq!(hanging.scenario.initial_angle_deg, 180.0);
        assert!(hanging.scenario.steps.is_empty());
    }
}
