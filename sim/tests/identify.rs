//! `controller identify` on the simulated rig: a cart unlike its model is measured over the
//! bus, and the configuration it gives balances that cart; a rotary arm unlike its model gives
//! its motor's constants, its damping and its pendulum.

use controller::identify::analysis::{Identified, analyse};
use controller::identify::outcome::{self, Conclusion};
use sim::{SimOptions, run};

/// Identify the rig `config` describes (its truth included), as `controller identify --sim`.
fn identify(config: &rig::Config) -> (Identified, Conclusion) {
    let out = run(
        &outcome::experiment_config(config),
        &SimOptions {
            identify: Some(outcome::experiment_spec(config)),
            ..SimOptions::default()
        },
    )
    .unwrap();
    assert_eq!(
        out.stop,
        controller::control::supervisor::StopCause::ExperimentDone
    );
    let id = analyse(
        &out.experiment,
        &outcome::experiment_spec(config),
        &outcome::mechanism(config),
    )
    .unwrap();
    let conclusion = outcome::conclude(config, &id);
    (id, conclusion)
}

fn within(value: f64, truth: f64, relative: f64) -> bool {
    ((value - truth) / truth).abs() <= relative
}

/// Document 000's model, a rig that differs from it in every value identification measures.
const UNLIKE_ITS_MODEL: &str = "
[truth]
cart_encoder_direction = -1
[truth.cart]
servo_time_constant_s = 0.025
servo_gain = 0.8
velocity_bias_m_s = 0.02
length_m = 0.30
[encoders]
cart_noise_counts = 2.0
pendulum_noise_counts = 2.0
";

#[test]
fn a_cart_unlike_its_model_is_identified_and_then_balanced_with_what_was_found() {
    let config = rig::Config::from_toml_str(UNLIKE_ITS_MODEL).unwrap();
    let (id, conclusion) = identify(&config);
    let s = &id.servo;
    assert!(within(s.time_constant_s.value, 0.025, 0.03), "{s:?}");
    assert!(within(s.gain.value, 0.8, 0.03), "{s:?}");
    let found = &conclusion.config;
    // The drive's 20 mm/s demand offset, in its measured target scale (0.8 of the model's).
    assert!(
        (found.controller.velocity_bias_m_s - 0.8 * 0.02).abs() < 0.002,
        "{:?}",
        found.controller
    );
    let scale = found.catalogue.scaling.drive_target_per_unit;
    assert!(within(scale, 0.8e-6, 0.03), "{scale}");
    assert!(within(found.plant.cart.length_m, 0.30, 0.01), "{id:?}");
    assert_eq!(found.controller.position_sign, -1.0);
    assert_eq!(found.controller.angle_sign, 1.0);
    assert_eq!(found.controller.command_sign, 1.0);

    // The same rig, balanced with what identification wrote: document 000's 0.1 m step with
    // integral action, the encoders without noise so that the end is the loop's, not the noise's.
    let mut balance = found.clone();
    balance.controller.integral = true;
    balance.encoders.cart_noise_counts = 0.0;
    balance.encoders.pendulum_noise_counts = 0.0;
    // Integral action takes the bias out slowly: 15 s, as for document 000's offset.
    balance.scenario.duration_s = 15.0;
    let out = run(&balance, &SimOptions::default()).unwrap();
    assert!(!out.stop.is_fault(), "{}", out.stop);
    assert!(out.summary.final_error.abs() < 0.001, "{}", out.summary);
}

/// Document 001's rotary rig unlike its model: motor constants ×1.15, arm damping, pendulum
/// inertia ×1.2, the arm encoder reversed, 2 counts of noise.
const ROTARY_UNLIKE_ITS_MODEL: &str = "
[plant]
kind = \"rotary\"
[truth]
cart_encoder_direction = -1
[truth.rotary]
back_emf_v_s_rad = 0.038341
torque_constant_n_m_a = 0.038341
arm_damping_n_m_s_rad = 1.0e-4
pendulum_inertia_kg_m2 = 2.13639e-4
[encoders]
cart_noise_counts = 2.0
pendulum_noise_counts = 2.0
";

#[test]
fn a_rotary_arm_unlike_its_model_gives_its_motor_damping_and_pendulum_within_3_percent() {
    let config = rig::Config::from_toml_str(ROTARY_UNLIKE_ITS_MODEL).unwrap();
    let (id, conclusion) = identify(&config);
    let truth = config.truth.rotary.apply(&config.plant.rotary);
    let r = id.rotary.expect("the rotary analysis");
    let held_hz =
        (truth.gravity_torque_n_m / truth.pendulum_inertia_kg_m2).sqrt() / std::f64::consts::TAU;
    let table = config.plant.rotary.physical();
    let jp = truth.pendulum_inertia_kg_m2 - table.pendulum_mass_kg * table.pendulum_com_m.powi(2);
    for (what, got, want) in [
        ("K_m", r.back_emf_v_s_rad.value, 0.038341),
        ("B_r", r.arm_damping_n_m_s_rad.value, 1.0e-4),
        ("held frequency", r.held_swing_hz.value, held_hz),
        (
            "c",
            r.pendulum_inertia_about_pivot_kg_m2.value,
            truth.pendulum_inertia_kg_m2,
        ),
        ("J_p", r.pendulum_inertia_kg_m2.value, jp),
    ] {
        eprintln!("{what}: identified {got:.6e}, truth {want:.6e}");
        assert!(
            within(got, want, 0.03),
            "{what}: {got} against {want}: {r:?}"
        );
    }
    assert_eq!((id.position_sign, id.angle_sign), (-1.0, 1.0), "{id:?}");
    let found = &conclusion.config;
    assert_eq!(found.controller.position_sign, -1.0);
    assert_eq!(found.controller.angle_sign, 1.0);
}
