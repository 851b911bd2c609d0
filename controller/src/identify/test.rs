//! The whole identification against the plant's own physics, no bus: the experiment commands
//! a cart (or a rotary arm) whose truth differs from the model in every parameter
//! identification measures.

use plant::{CartParams, CartPlant, RotaryParams, RotaryPhysical, RotaryPlant};

use super::analysis::{Mechanism, RotaryKnown, analyse};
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
    /// How late the cycles' SYNCs come, each after its nominal instant `k·Ts`: the scale of a
    /// half-normal lateness, in s (a loaded host's late timers); 0 for a punctual clock.
    sync_lateness_s: f64,
    /// Every this many cycles the SYNC misses its slot and comes a period later (a stall
    /// longer than a period: the controller skips the cycle); 0 for never.
    skip_every: u32,
    /// Every this many cycles the encoders answer after the next SYNC (a stalled sensor
    /// node): that cycle holds the values before, the next one takes the late answer as its
    /// own; 0 for never.
    late_answer_every: u32,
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
    let spec = ExperimentSpec::cart(
        ts,
        nominal.servo_gain,
        nominal.servo_time_constant_s,
        nominal.length_m,
        9.81,
    );
    let mut experiment = Experiment::new(spec);
    let mut noise = Noise(0x2545_F491_4F6C_DD1D);
    let (cart_count, angle_count) = (10e-6, std::f64::consts::TAU / 4096.0);
    let mut pending = vec![0.0; truth.delay_samples];
    let mut late = Noise(0xD1B5_4A32_D192_ED03);
    let mut lateness = || truth.sync_lateness_s * late.gaussian().abs();
    let (mut cycle, mut now) = (0u32, lateness());
    let mut reported: Option<(f64, f64)> = None;
    let mut late: Option<(f64, f64)> = None;
    loop {
        let [x, _, phi, _] = plant.state();
        let read = |si: f64, count: f64, sign: f64, n: f64| {
            ((sign * si / count + n).floor() + 0.5) * count
        };
        let answer = (
            read(
                x,
                cart_count,
                truth.position_sign,
                truth.noise_counts * noise.gaussian(),
            ),
            read(
                phi,
                angle_count,
                truth.angle_sign,
                truth.noise_counts * noise.gaussian(),
            ),
        );
        let late_now = truth.late_answer_every > 0
            && cycle > 0
            && cycle.is_multiple_of(truth.late_answer_every)
            && reported.is_some();
        let ((position, angle), fresh) = match (late_now, late.take()) {
            (true, _) => {
                late = Some(answer);
                (reported.unwrap_or(answer), false)
            }
            (false, Some(before)) => (before, true),
            (false, None) => (answer, true),
        };
        reported = Some((position, angle));
        let sample = Sample {
            time_s: now,
            position,
            angle,
            fresh,
        };
        let command = match experiment.step(sample) {
            Step::Command(u) => u,
            Step::Done => break,
            Step::Fault(f) => panic!("{f}"),
        };
        pending.push(command);
        let applied = pending.remove(0);
        cycle += 1;
        if truth.skip_every > 0 && cycle % truth.skip_every == 0 {
            cycle += 1;
        }
        let next = f64::from(cycle) * ts + lateness();
        for _ in 0..10 {
            plant.step(applied, (next - now) / 10.0);
        }
        now = next;
    }
    analyse(
        experiment.rows(),
        &spec,
        &Mechanism::Cart { gravity_m_s2: 9.81 },
    )
    .unwrap()
}

fn within(value: f64, truth: f64, relative: f64) -> bool {
    ((value - truth) / truth).abs() <= relative
}

/// Document 000's cart unlike its model in every value identify measures, sampled on time.
fn unlike_the_model() -> Truth {
    Truth {
        time_constant_s: 0.025,
        gain: 0.8,
        bias_m_s: 0.02,
        length_m: 0.30,
        friction_per_s: 0.05,
        position_sign: -1.0,
        angle_sign: 1.0,
        noise_counts: 2.0,
        delay_samples: 1,
        sync_lateness_s: 0.0,
        skip_every: 0,
        late_answer_every: 0,
    }
}

#[test]
fn a_cart_unlike_its_model_is_identified_within_the_tolerances() {
    let id = identify(&unlike_the_model());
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
fn a_cart_sampled_by_late_syncs_is_identified_on_the_instants_it_was_sampled_at() {
    // SYNCs late by |N(0, 2 ms)| (p50 1.3 ms, p99 5 ms) and one cycle in 14 skipped, a loaded
    // host's. On the nominal grid k·Ts the same record gives T 34.1 ms (+37 %), K 0.882 and
    // l 0.259 m (−14 %) (without the skips: T 23.7 ms, −5 %); on the instants it was sampled
    // at, T 24.95 ms, K 0.8001 and l within 1 %.
    let id = identify(&Truth {
        sync_lateness_s: 0.002,
        skip_every: 14,
        ..unlike_the_model()
    });
    let s = &id.servo;
    assert!(within(s.time_constant_s.value, 0.025, 0.03), "{s:?}");
    assert!(within(s.gain.value, 0.8, 0.03), "{s:?}");
    assert!((s.bias.value - 0.02).abs() < 0.002, "{s:?}");
    assert!(within(id.length_m.value, 0.30, 0.01), "{id:?}");
}

#[test]
fn both_signs_are_found_on_the_instants_of_a_guest_that_skips_every_third_cycle() {
    // SYNCs late by |N(0, 2.5 ms)| and one cycle in 3 skipped: the pendulum's sign comes from
    // the model's swing simulated over the sampled instants. Simulated on the nominal grid,
    // the model's swing runs a third slow and the sign comes out wrong.
    let id = identify(&Truth {
        sync_lateness_s: 0.0025,
        skip_every: 3,
        ..unlike_the_model()
    });
    assert_eq!((id.position_sign, id.angle_sign), (-1.0, 1.0), "{id:?}");
}

#[test]
fn answers_a_cycle_late_weigh_nothing_in_the_fits() {
    // One cycle in 15 without encoder answers, taken in the next cycle instead (what a guest
    // whose sensor node stalls past a period shows). The rows of both cycles weigh nothing:
    // with them, T 26.8 ms (+7 %).
    let id = identify(&Truth {
        late_answer_every: 15,
        ..unlike_the_model()
    });
    let s = &id.servo;
    assert!(within(s.time_constant_s.value, 0.025, 0.03), "{s:?}");
    assert!(within(s.gain.value, 0.8, 0.03), "{s:?}");
    assert!((s.dead_time_s.value - 0.01).abs() < 0.001, "{s:?}");
    assert!(within(id.length_m.value, 0.30, 0.01), "{id:?}");
    assert_eq!((id.position_sign, id.angle_sign), (-1.0, 1.0), "{id:?}");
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
        sync_lateness_s: 0.0,
        skip_every: 0,
        late_answer_every: 0,
    };
    let id = identify(&truth);
    assert_eq!((id.position_sign, id.angle_sign), (1.0, -1.0), "{id:?}");
    assert!(within(id.servo.time_constant_s.value, 0.01, 0.03), "{id:?}");
    assert!(within(id.length_m.value, 0.225, 0.005), "{id:?}");
    assert!(id.servo.dead_time_s.value < 0.002, "{id:?}");
}

/// Run document 001's experiment against the rotary `truth` read by 4096-count encoders, the
/// arm's counting `arm_sign`: the record's analysis, and the arm's largest excursion from its
/// start over the servo stage (rad).
fn identify_rotary(
    truth: &RotaryPhysical,
    arm_sign: f64,
    noise_counts: f64,
) -> (super::analysis::Identified, f64) {
    let ts = 0.01;
    let table = RotaryPhysical::document_001();
    let model = RotaryParams::printed();
    let params = model.with_physical_change(&table, truth);
    let mut plant = RotaryPlant::new(params, [0.0, std::f64::consts::PI, 0.0, 0.0]);
    let damping = model.back_emf_damping + model.arm_damping_n_m_s_rad;
    let spec = ExperimentSpec::rotary(
        ts,
        model.torque_per_volt / damping,
        model.arm_inertia_kg_m2 / damping,
        (model.arm_inertia_kg_m2 * model.gravity_torque_n_m
            / (model.arm_inertia_kg_m2 * model.pendulum_inertia_kg_m2
                - model.coupling_kg_m2.powi(2)))
        .sqrt()
            / std::f64::consts::TAU,
    );
    let mut experiment = Experiment::new(spec);
    let mut noise = Noise(0x2545_F491_4F6C_DD1D);
    let count = std::f64::consts::TAU / 4096.0;
    let read = |si: f64, sign: f64, n: f64| ((sign * si / count + n).floor() + 0.5) * count;
    loop {
        let [theta, alpha, _, _] = plant.state();
        let sample = Sample {
            time_s: experiment.rows().len() as f64 * ts,
            position: read(theta, arm_sign, noise_counts * noise.gaussian()),
            angle: read(alpha, 1.0, noise_counts * noise.gaussian()),
            fresh: true,
        };
        let volts = match experiment.step(sample) {
            Step::Command(u) => u,
            Step::Done => break,
            Step::Fault(f) => panic!("{f}"),
        };
        for _ in 0..10 {
            plant.step(volts, ts / 10.0);
        }
    }
    let known = RotaryKnown {
        arm_inertia_kg_m2: model.arm_inertia_kg_m2,
        coupling_kg_m2: model.coupling_kg_m2,
        gravity_torque_n_m: model.gravity_torque_n_m,
        resistance_ohm: table.resistance_ohm,
        pendulum_mass_kg: table.pendulum_mass_kg,
        pendulum_com_m: table.pendulum_com_m,
        gravity_m_s2: table.gravity_m_s2,
    };
    let rows = experiment.rows();
    let excursion = rows
        .iter()
        .filter(|r| r.stage == super::experiment::Stage::Servo)
        .map(|r| (r.position - rows[0].position).abs())
        .fold(0.0, f64::max);
    let id = analyse(rows, &spec, &Mechanism::Rotary(known)).unwrap();
    (id, excursion)
}

#[test]
fn a_rotary_arm_unlike_its_model_gives_its_motor_and_pendulum() {
    let table = RotaryPhysical::document_001();
    let truth = RotaryPhysical {
        back_emf_v_s_rad: 1.15 * table.back_emf_v_s_rad,
        torque_constant_n_m_a: 1.15 * table.torque_constant_n_m_a,
        arm_damping_n_m_s_rad: 1e-4,
        pendulum_inertia_kg_m2: 1.2 * table.pendulum_inertia_kg_m2,
        ..table
    };
    let (id, excursion) = identify_rotary(&truth, -1.0, 2.0);
    // The hold's velocity term damps the arm: the pulses move it ~0.2 rad, never past 0.3.
    assert!(
        excursion < 0.3,
        "the arm swung {excursion} rad from its start"
    );
    let r = id.rotary.unwrap();
    let moved = RotaryParams::printed().with_physical_change(&table, &truth);
    let held_hz =
        (moved.gravity_torque_n_m / moved.pendulum_inertia_kg_m2).sqrt() / std::f64::consts::TAU;
    assert_eq!((id.position_sign, id.angle_sign), (-1.0, 1.0), "{id:?}");
    assert!(
        within(r.back_emf_v_s_rad.value, truth.back_emf_v_s_rad, 0.03),
        "{r:?}"
    );
    assert!(within(r.arm_damping_n_m_s_rad.value, 1e-4, 0.03), "{r:?}");
    assert!(within(r.held_swing_hz.value, held_hz, 0.03), "{r:?}");
    assert!(
        within(
            r.pendulum_inertia_about_pivot_kg_m2.value,
            moved.pendulum_inertia_kg_m2,
            0.03
        ),
        "{r:?}"
    );
    // The servo's own figures: G = e/(f + B_r), τ = a/(f + B_r).
    let total = moved.back_emf_damping + moved.arm_damping_n_m_s_rad;
    assert!(
        within(id.servo.gain.value, moved.torque_per_volt / total, 0.01),
        "{id:?}"
    );
    assert!(
        within(
            id.servo.time_constant_s.value,
            moved.arm_inertia_kg_m2 / total,
            0.01
        ),
        "{id:?}"
    );
}
