//! `controller identify` on the simulated rig: a cart unlike its model is measured over the
//! bus, and the configuration it gives balances that cart; the rotary arm's motor constant and
//! its pendulum's frequency.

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
    let id = analyse(&out.experiment, config.timing.sample_period_s, 9.81).unwrap();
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
    assert!(
        (found.controller.velocity_bias_m_s - 0.02).abs() < 0.002,
        "{:?}",
        found.controller
    );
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
