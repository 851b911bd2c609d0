//! The whole identification against the plant's own physics, no bus: the experiment commands
//! a cart whose truth differs from the model in every parameter identification measures.

use plant::{CartParams, CartPlant};

use super::analysis::analyse;
use super::experiment::{Experiment, ExperimentSpec, Sample, Step};

/// A deterministic Gaussian noise source (xorshift, sum of twelve uniforms).
struct Noise(u64);

impl Noise {
    fn gaussian(&mut self) -> f64 {
        let mut sum = 0.0;
        for _ in 0..12 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            sum += (self.0 >> 11) as f64 / (1u64 << 53) as f64;
        }
        sum - 6.0
    }
}

struct Truth {
    time_constant_s: f64,
    gain: f64,
    bias_m_s: f64,
    length_m: f64,
    friction_per_s: f64,
    position_sign: f64,
    angle_sign: f64,
    noise_counts: f64,
    /// Samples between computing a command and the drive applying it.
    delay_samples: usize,
}

/// Run the experiment against `truth`; the record's analysis.
fn identify(truth: &Truth) -> super::analysis::Identified {
    let ts = 0.01;
    let mut params = CartParams::document_000();
    params.servo_time_constant_s = truth.time_constant_s;
    params.servo_gain = truth.gain;
    params.length_m = truth.length_m;
    params.pivot_friction_per_s = truth.friction_per_s;
    let mut plant = CartPlant::new(params, [0.0, 0.0, std::f64::consts::PI, 0.0])
        .with_command_bias(truth.bias_m_s / truth.gain);
    let nominal = CartParams::document_000();
    let spec = ExperimentSpec::cart(ts, nominal.servo_gain, nominal.length_m, 9.81);
    let mut experiment = Experiment::new(spec);
    let mut noise = Noise(0x2545_F491_4F6C_DD1D);
    let (cart_count, angle_count) = (10e-6, std::f64::consts::TAU / 4096.0);
    let mut pending = vec![0.0; truth.delay_samples];
    loop {
        let [x, _, phi, _] = plant.state();
        let read = |si: f64, count: f64, sign: f64, n: f64| {
            ((sign * si / count + n).floor() + 0.5) * count
        };
        let sample = Sample {
            position: read(
                x,
                cart_count,
                truth.position_sign,
                truth.noise_counts * noise.gaussian(),
            ),
            angle: read(
                phi,
                angle_count,
                truth.angle_sign,
                truth.noise_counts * noise.gaussian(),
            ),
        };
        let command = match experiment.step(sample) {
            Step::Command(u) => u,
            Step::Done => break,
            Step::Fault(f) => panic!("{f}"),
        };
        pending.push(command);
        let applied = pending.remove(0);
        for _ in 0..10 {
            plant.step(applied, ts / 10.0);
        }
    }
    analyse(experiment.rows(), ts, 9.81).unwrap()
}

fn within(value: f64, truth: f64, relative: f64) -> bool {
    ((value - truth) / truth).abs() <= relative
}

#[test]
fn a_cart_unlike_its_model_is_identified_within_the_tolerances() {
    let truth = Truth {
        time_constant_s: 0.025,
        gain: 0.8,
        bias_m_s: 0.02,
        length_m: 0.30,
        friction_per_s: 0.05,
        position_sign: -1.0,
        angle_sign: 1.0,
        noise_counts: 2.0,
        delay_samples: 1,
    };
    let id = identify(&truth);
    let s = &id.servo;
    assert_eq!(id.position_sign, -1.0, "{id:?}");
    assert_eq!(id.angle_sign, 1.0, "{id:?}");
    assert!(within(s.time_constant_s.value, 0.025, 0.03), "{s:?}");
    assert!(within(s.gain.value, 0.8, 0.03), "{s:?}");
    assert!((s.bias.value - 0.02).abs() < 0.002, "{s:?}");
    assert!((s.dead_time_s.value - 0.01).abs() < 0.002, "{s:?}");
    assert!(within(id.length_m.value, 0.30, 0.01), "{id:?}");
    assert!(
        (id.pivot_friction_per_s.value - 0.05).abs() < 0.01,
        "{id:?}"
    );
}

#[test]
fn a_reversed_pendulum_sensor_is_found_and_document_000s_cart_matches_its_model() {
    let truth = Truth {
        time_constant_s: 0.01,
        gain: 1.0,
        bias_m_s: 0.0,
        length_m: 0.225,
        friction_per_s: 0.0,
        position_sign: 1.0,
        angle_sign: -1.0,
        noise_counts: 0.0,
        delay_samples: 0,
    };
    let id = identify(&truth);
    assert_eq!((id.position_sign, id.angle_sign), (1.0, -1.0), "{id:?}");
    assert!(within(id.servo.time_constant_s.value, 0.01, 0.03), "{id:?}");
    assert!(within(id.length_m.value, 0.225, 0.005), "{id:?}");
    assert!(id.servo.dead_time_s.value < 0.002, "{id:?}");
}
