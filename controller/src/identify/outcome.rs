//! What an identification means for the configuration (pure): the experiment a configuration
//! asks for, each identified value beside the configured one, and the configuration with the
//! identified values in place.
//!
//! Never reads or writes a file: `controller identify` does that with what this returns.

use std::f64::consts::TAU;

use rig::{Config, PlantKind};

use super::analysis::{Identified, Mechanism, RotaryKnown};
use super::experiment::ExperimentSpec;
use super::fit::Estimate;

/// How many standard deviations apart an identified and a configured value must be to be
/// marked as differing.
pub const DIFFERS_SIGMAS: f64 = 3.0;

/// The experiment `config` asks for: the plant's defaults, then the `[identify]` table.
pub fn experiment_spec(config: &Config) -> ExperimentSpec {
    let ts = config.timing.sample_period_s;
    let mut spec = match config.plant.kind {
        PlantKind::Cart => {
            let c = &config.plant.cart;
            ExperimentSpec::cart(
                ts,
                c.servo_gain,
                c.servo_time_constant_s,
                c.length_m,
                c.gravity_m_s2,
            )
        }
        PlantKind::Rotary => {
            let model = Rotary::model(config);
            ExperimentSpec::rotary(
                ts,
                model.gain_rad_s_v,
                model.time_constant_s,
                model.free_swing_hz,
            )
        }
    };
    let i = &config.identify;
    spec.travel = i.travel.unwrap_or(spec.travel);
    spec.pulse = i.pulse.unwrap_or(spec.pulse);
    spec.pulse_s = i.pulse_s.unwrap_or(spec.pulse_s);
    spec.probe_pulse = i.probe_pulse.unwrap_or(spec.probe_pulse);
    spec.probe_s = i.probe_s.unwrap_or(spec.probe_s);
    spec.hold_per_s = i.hold_per_s.unwrap_or(spec.hold_per_s);
    spec.hold_velocity = i.hold_velocity.unwrap_or(spec.hold_velocity);
    spec.rest_s = i.rest_s.unwrap_or(spec.rest_s);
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

/// What the analysis of a record from `config`'s rig takes as known.
pub fn mechanism(config: &Config) -> Mechanism {
    match config.plant.kind {
        PlantKind::Cart => Mechanism::Cart {
            gravity_m_s2: config.plant.cart.gravity_m_s2,
        },
        PlantKind::Rotary => Mechanism::Rotary(Rotary::model(config).known),
    }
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
    /// Natural frequency of the hanging pendulum and the unpowered arm swinging together,
    /// √(a·d/(a·c − b²))/2π, in Hz: the resonance a voltage drive excites.
    free_swing_hz: f64,
    /// K_t = R_m·e, in N·m/A.
    torque_constant_n_m_a: f64,
    /// B_r, in N·m·s/rad.
    arm_damping_n_m_s_rad: f64,
    /// c = J_p + M_p·l_p², in kg·m².
    pendulum_inertia_about_pivot_kg_m2: f64,
    /// B_p, in N·m·s/rad.
    pendulum_damping_n_m_s_rad: f64,
    /// The constants the analysis takes from the model.
    known: RotaryKnown,
}

impl Rotary {
    fn model(config: &Config) -> Rotary {
        let p = config.plant.rotary.params();
        let table = config.plant.rotary.physical();
        let damping = p.back_emf_damping + p.arm_damping_n_m_s_rad;
        Rotary {
            gain_rad_s_v: p.torque_per_volt / damping,
            time_constant_s: p.arm_inertia_kg_m2 / damping,
            back_emf_v_s_rad: p.back_emf_damping / p.torque_per_volt,
            swing_hz: (p.gravity_torque_n_m / p.pendulum_inertia_kg_m2).sqrt() / TAU,
            free_swing_hz: (p.arm_inertia_kg_m2 * p.gravity_torque_n_m
                / (p.arm_inertia_kg_m2 * p.pendulum_inertia_kg_m2 - p.coupling_kg_m2.powi(2)))
            .sqrt()
                / TAU,
            torque_constant_n_m_a: p.torque_per_volt * table.resistance_ohm,
            arm_damping_n_m_s_rad: p.arm_damping_n_m_s_rad,
            pendulum_inertia_about_pivot_kg_m2: p.pendulum_inertia_kg_m2,
            pendulum_damping_n_m_s_rad: p.pendulum_damping_n_m_s_rad,
            known: RotaryKnown {
                arm_inertia_kg_m2: p.arm_inertia_kg_m2,
                coupling_kg_m2: p.coupling_kg_m2,
                gravity_torque_n_m: p.gravity_torque_n_m,
                resistance_ohm: table.resistance_ohm,
                pendulum_mass_kg: table.pendulum_mass_kg,
                pendulum_com_m: table.pendulum_com_m,
                gravity_m_s2: table.gravity_m_s2,
            },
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
            // The experiment sent `command_per_u` of demand per u (the model's gain in the
            // velocity modes, 1 V per u in voltage mode) and the cart moved K per u. A velocity
            // drive is commanded in its own units: the overlay keeps the wire value per u the
            // experiment sent, so the target's scale becomes what the drive was measured to do
            // per unit (SI cart velocity per unit of 0x60FF), and the model's gain K.
            let velocity_mode = config.drive.mode != rig::DriveMode::Voltage;
            let scale = &config.catalogue.scaling;
            let target_per_unit = if velocity_mode {
                let per_unit = scale.drive_target_per_unit / model.servo_gain;
                Estimate {
                    value: servo.gain.value * per_unit,
                    sigma: servo.gain.sigma * per_unit,
                }
            } else {
                exact(scale.drive_target_per_unit)
            };
            // The fitted bias is a velocity at the cart: the drive's demand offset in the
            // overlay's target scale, cancelled through the new gain (−b/K per command).
            let demand_per_u = if velocity_mode {
                1.0
            } else {
                1.0 / servo.gain.value
            };
            let demand_bias = Estimate {
                value: servo.bias.value * demand_per_u,
                sigma: servo.bias.sigma * demand_per_u,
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
                    "catalogue.scaling.drive_target_per_unit",
                    "m/s per unit",
                    Some(scale.drive_target_per_unit),
                    target_per_unit,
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
            out.catalogue.scaling.drive_target_per_unit = target_per_unit.value;
            out.controller.velocity_bias_m_s = demand_bias.value;
            if velocity_mode {
                notes.push(format!(
                    "the drive moved the cart {:.5} m/s per m/s demanded: the overlay keeps \
                     the commands the drive was measured under (the same wire value per u) by \
                     writing the model's gain K into plant.cart.servo_gain and the drive's \
                     real scale into catalogue.scaling.drive_target_per_unit",
                    servo.gain.value / model.servo_gain,
                ));
            }
        }
        PlantKind::Rotary => {
            let model = Rotary::model(config);
            let known = &model.known;
            let point = known.pendulum_mass_kg * known.pendulum_com_m.powi(2);
            findings.extend([
                Finding::new(
                    "arm velocity per volt G",
                    "rad/s/V",
                    Some(model.gain_rad_s_v),
                    servo.gain,
                ),
                Finding::new(
                    "arm time constant τ",
                    "s",
                    Some(model.time_constant_s),
                    servo.time_constant_s,
                ),
                Finding::new("arm voltage offset", "rad/s", None, servo.bias),
                Finding::new("drive dead time", "s", None, servo.dead_time_s),
                Finding::new(
                    "pendulum swing, arm free",
                    "Hz",
                    None,
                    id.swing.natural_frequency_hz,
                ),
            ]);
            if let Some(r) = &id.rotary {
                let document_jp = |c: f64| {
                    let f = (known.gravity_torque_n_m / c).sqrt() / TAU;
                    known.pendulum_mass_kg * known.gravity_m_s2 * known.pendulum_com_m
                        / (4.0 * std::f64::consts::PI.powi(2) * f * f)
                };
                findings.extend([
                    Finding::new(
                        "motor back-EMF constant K_m",
                        "V·s/rad",
                        Some(model.back_emf_v_s_rad),
                        r.back_emf_v_s_rad,
                    ),
                    Finding::new(
                        "motor torque constant K_t",
                        "N·m/A",
                        Some(model.torque_constant_n_m_a),
                        r.torque_constant_n_m_a,
                    ),
                    Finding::new(
                        "arm damping B_r",
                        "N·m·s/rad",
                        Some(model.arm_damping_n_m_s_rad),
                        r.arm_damping_n_m_s_rad,
                    ),
                    Finding::new(
                        "pendulum natural frequency (arm held)",
                        "Hz",
                        Some(model.swing_hz),
                        r.held_swing_hz,
                    ),
                    Finding::new(
                        "pendulum inertia about the pivot c",
                        "kg·m²",
                        Some(model.pendulum_inertia_about_pivot_kg_m2),
                        r.pendulum_inertia_about_pivot_kg_m2,
                    ),
                    Finding::new(
                        "pendulum inertia J_p = c − M_p·l_p²",
                        "kg·m²",
                        Some(model.pendulum_inertia_about_pivot_kg_m2 - point),
                        r.pendulum_inertia_kg_m2,
                    ),
                    Finding::new(
                        "J_p = M_p·g·l_p/(4π²f²) (document 001)",
                        "kg·m²",
                        Some(document_jp(model.pendulum_inertia_about_pivot_kg_m2)),
                        r.document_pendulum_inertia_kg_m2,
                    ),
                    Finding::new(
                        "pendulum damping B_p",
                        "N·m·s/rad",
                        Some(model.pendulum_damping_n_m_s_rad),
                        r.pendulum_damping_n_m_s_rad,
                    ),
                ]);
            }
            notes.push(format!(
                "taken as known (no current is measured): the arm's inertia a = J_eq + M_p·r² = \
                 {:.4e} kg·m² of the model, R_m = {} Ω, K_t = K_m (an ideal DC motor's SI \
                 constants); then e = a·G/τ, K_t = R_m·e, B_r = a/τ − K_t·K_m/R_m",
                known.arm_inertia_kg_m2, known.resistance_ohm
            ));
            notes.push(format!(
                "the free swing is of pendulum and unpowered arm together; with b = {:.4e} \
                 kg·m² and d = {:.4e} N·m of the model its mode gives c and B_p, and the \
                 frequency with the arm held is √(d/c)/2π. Document 001's formula \
                 M_p·g·l_p/(4π²f²) at that frequency is the inertia about the pivot c (to the \
                 model's d against the table's M_p·g·l_p), not the table's J_p",
                known.coupling_kg_m2, known.gravity_torque_n_m
            ));
            notes.push(
                "the rotary model takes its constants from document 001's table, so no \
                 configuration key holds these values: they are reported only"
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
                reaction: None,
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
            rotary: None,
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
        // 0.016 m/s at the cart: in the drive's measured target scale (0.8 µm/s of cart per
        // unit) its demand offset is 0.016 m/s, cancelled by −0.016/0.8 = −0.02 u.
        assert!((c.config.controller.velocity_bias_m_s - 0.016).abs() < 1e-12);
        assert!((c.config.catalogue.scaling.drive_target_per_unit - 0.8e-6).abs() < 1e-18);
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
    fn the_overlay_commands_the_drive_as_it_was_measured_and_models_what_it_does() {
        // The experiment ran with the model's K = 1 m/s per u; the cart moved 0.8 m/s per u.
        let config = Config::default();
        let before = crate::plan::plan(&config).unwrap();
        let c = conclude(&config, &identified(1.0, 0.8, 0.016));
        let after = crate::plan::plan(&c.config).unwrap();
        for u in [-0.37, 0.001, 0.08, 1.0] {
            // The same wire value per u as during the experiment ...
            let wire =
                |p: &crate::plan::Plan| p.target_to_wire(p.command_sign * u * p.command_per_u);
            assert_eq!(wire(&after), wire(&before), "u = {u}");
        }
        // ... and the model's gain is what the drive does with it.
        assert_eq!(after.command_per_u, 0.8);
        assert_eq!(c.config.plant.cart.servo_gain, 0.8);
        // The drive's offset is cancelled in its own units: −b/K per command.
        assert!((after.command_offset_u + 0.016 / 0.8).abs() < 1e-12);
        // In voltage mode the wire carries volts: the scale stays, the offset is b/K per volt.
        let mut voltage = Config::default();
        voltage.drive.mode = rig::DriveMode::Voltage;
        let c = conclude(&voltage, &identified(1.0, 0.8, 0.016));
        assert_eq!(
            c.config.catalogue.scaling.drive_target_per_unit,
            voltage.catalogue.scaling.drive_target_per_unit
        );
        assert!((c.config.controller.velocity_bias_m_s - 0.02).abs() < 1e-12);
    }

    #[test]
    fn the_spec_takes_the_identify_table_over_the_plant_defaults() {
        let mut config = Config::default();
        config.identify.travel = Some(0.03);
        let spec = experiment_spec(&config);
        assert_eq!(spec.travel, 0.03);
        assert_eq!(spec.pulse, 0.08);
        // The rotary arm's own defaults, and its keys over them.
        let rotary = Config::from_toml_str(
            "[plant]\nkind = \"rotary\"\n[identify]\npulse_s = 2.0\nhold_velocity = 0.0\nprobe_pulse = 0.3\n",
        )
        .unwrap();
        let spec = experiment_spec(&rotary);
        assert_eq!(
            (spec.pulse, spec.pulse_s, spec.probe_pulse),
            (0.05, 2.0, 0.3)
        );
        assert_eq!(
            (spec.hold_velocity, spec.rest_s, spec.travel),
            (0.0, 3.0, 0.5)
        );
        assert!(!spec.hold_during_swing);
        assert!(spec.max_time_constant_s() > 10.0, "{spec:?}");
        let hanging = experiment_config(&config);
        assert_eq!(hanging.scenario.initial_angle_deg, 180.0);
        assert!(hanging.scenario.steps.is_empty());
    }
}
