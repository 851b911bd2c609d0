//! Closed-loop swing-up on the emulator's physics: from hanging down to balanced, both plants.
//!
//! The loop samples the plant every 10 ms and holds the command over the sample (zero-order
//! hold) while the physics runs at 1 kHz. The swing-up law drives until it hands over to a
//! balancing LQR with the gains printed in the source documents; the run lasts 20 s, so a
//! catch that is lost again, or a pendulum that never settles, shows as "not balanced".
//!
//! Run with `--nocapture` to see the figures (time to balance, peak travel, peak command).

use controller::control::swing_up::{Mode, SwingUp, wrap_angle};
use plant::{CartParams, CartPlant, PendulumModel, Plant, RotaryParams, RotaryPlant, Simulator};
use std::f64::consts::PI;

/// Document 000's DLQR gain (Ts = 10 ms, Q = diag(1, 0, 1, 0), R = 1), u = −k·x.
const CART_DLQR: [f64; 4] = [-0.9286, -2.2354, -3.6533, -0.5351];
/// Document 001's LQR gain (Q = diag(25, 25, 1, 1), R = 1), u = −K·x.
const ROTARY_LQR: [f64; 4] = [-5.0000, 86.7103, -2.7431, 11.5722];

const SAMPLE_PERIOD_S: f64 = 0.01;
const PHYSICS_STEPS_PER_SAMPLE: usize = 10;
const RUN_S: f64 = 20.0;
const DEADLINE_S: f64 = 10.0;
const U_MAX: f64 = 10.0;

/// Document 000's cart encoder: 10 µm per count.
const CART_COUNT_M: f64 = 10e-6;
/// A 4096 counts/rev rotary encoder.
const ANGLE_COUNT_RAD: f64 = 2.0 * PI / 4096.0;

/// What the loop sees of the plant.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Sensing {
    /// The true state.
    Exact,
    /// Quantised positions (10 µm cart, 4096 counts/rev angles), velocities by backward
    /// differences over one sample — the documents' own estimator.
    Encoders,
}

/// One closed-loop experiment.
#[derive(Debug, Clone, Copy)]
struct Setup {
    /// Apply each command one sample late (cyclic synchronous mode).
    delayed: bool,
    sensing: Sensing,
}

const IDEAL: Setup = Setup {
    delayed: false,
    sensing: Sensing::Exact,
};

struct Outcome {
    /// When the balancing law last took over, if it then held the pendulum, settled, to the end.
    balanced_at_s: Option<f64>,
    /// Peak |x| (cart, m) or |θ| (rotary, rad) over the whole run.
    peak_position: f64,
    /// Peak |u| sent to the plant.
    peak_command: f64,
    /// The plant reported its travel limit or an end stop at some step.
    beyond_limit: bool,
    /// Swing-up → balance switches.
    catches: u32,
    final_state: [f64; 4],
}

impl Outcome {
    fn print(&self, name: &str) {
        eprintln!(
            "{name:<44} balanced at {:>5} s  peak |pos| {:.3}  peak |u| {:5.2}  catches {}  \
             beyond limit {}",
            self.balanced_at_s
                .map_or("never".to_string(), |t| format!("{t:.2}")),
            self.peak_position,
            self.peak_command,
            self.catches,
            self.beyond_limit,
        );
    }
}

/// State layout of each plant: (position, velocity, angle, rate) indices.
fn layout(plant: &Plant) -> [usize; 4] {
    if plant.is_rotary() {
        [0, 2, 1, 3]
    } else {
        [0, 1, 2, 3]
    }
}

/// Quantise positions and difference them, as a loop without an observer does.
struct Encoders {
    previous: Option<[f64; 4]>,
}

impl Encoders {
    fn measure(&mut self, truth: &[f64; 4], [p, v, a, r]: [usize; 4], rotary: bool) -> [f64; 4] {
        let position_count = if rotary {
            ANGLE_COUNT_RAD
        } else {
            CART_COUNT_M
        };
        let mut seen = [0.0; 4];
        seen[p] = (truth[p] / position_count).round() * position_count;
        seen[a] = (truth[a] / ANGLE_COUNT_RAD).round() * ANGLE_COUNT_RAD;
        let previous = self.previous.unwrap_or(seen);
        seen[v] = (seen[p] - previous[p]) / SAMPLE_PERIOD_S;
        seen[r] = (seen[a] - previous[a]) / SAMPLE_PERIOD_S;
        self.previous = Some(seen);
        seen
    }
}

/// Run swing-up then balance for [`RUN_S`] from the plant's state.
///
/// `lqr` is `u = −k·x` on the plant's four states; a fifth gain, if present, multiplies the
/// command still in flight (a design on the delay-augmented model).
fn run(plant: Plant, mut swing: SwingUp, lqr: impl AsRef<[f64]>, setup: Setup) -> Outcome {
    let lqr = lqr.as_ref();
    let indices = layout(&plant);
    let rotary = plant.is_rotary();
    let [position, _, angle, _] = indices;
    let mut sim = Simulator::new(
        plant,
        SAMPLE_PERIOD_S / PHYSICS_STEPS_PER_SAMPLE as f64,
        Vec::new(),
    );
    sim.release();
    let mut encoders = Encoders { previous: None };
    let (mut peak_position, mut peak_command) = (0.0f64, 0.0f64);
    let mut beyond_limit = false;
    let mut catches = 0;
    let mut balanced_since: Option<f64> = None;
    let mut in_flight = 0.0;
    let mut previous_command = 0.0;
    let samples = (RUN_S / SAMPLE_PERIOD_S).round() as usize;
    for k in 0..samples {
        let t = k as f64 * SAMPLE_PERIOD_S;
        let truth = sim.plant().state();
        let x = match setup.sensing {
            Sensing::Exact => truth,
            Sensing::Encoders => encoders.measure(&truth, indices, rotary),
        };
        let previous = swing.mode();
        let u = match swing.update(&x) {
            Mode::Balance => {
                let mut wrapped = x;
                wrapped[angle] = wrap_angle(x[angle]);
                let u = -lqr.iter().zip(wrapped).map(|(k, x)| k * x).sum::<f64>()
                    - lqr.get(4).map_or(0.0, |k| k * previous_command);
                u.clamp(-U_MAX, U_MAX)
            }
            Mode::SwingUp => swing.command(&x),
        };
        match (previous, swing.mode()) {
            (Mode::SwingUp, Mode::Balance) => {
                catches += 1;
                balanced_since = Some(t);
            }
            (Mode::Balance, Mode::SwingUp) => balanced_since = None,
            _ => {}
        }
        previous_command = u;
        let applied = if setup.delayed {
            std::mem::replace(&mut in_flight, u)
        } else {
            u
        };
        peak_command = peak_command.max(applied.abs());
        for _ in 0..PHYSICS_STEPS_PER_SAMPLE {
            let report = sim.step(applied);
            beyond_limit |= report.beyond_limit || report.hit_end_stop;
            peak_position = peak_position.max(sim.plant().state()[position].abs());
        }
    }
    let final_state = sim.plant().state();
    let settled = wrap_angle(final_state[angle]).abs() < 1f64.to_radians();
    Outcome {
        balanced_at_s: balanced_since.filter(|_| settled),
        peak_position,
        peak_command,
        beyond_limit,
        catches,
        final_state,
    }
}

fn cart_plant(params: CartParams, offset_rad: f64) -> Plant {
    Plant::Cart(CartPlant::new(params, [0.0, 0.0, PI + offset_rad, 0.0]))
}

fn rotary_plant(params: RotaryParams, offset_rad: f64) -> Plant {
    Plant::Rotary(RotaryPlant::new(params, [0.0, PI + offset_rad, 0.0, 0.0]))
}

fn cart_swing() -> SwingUp {
    SwingUp::cart(&CartParams::document_000())
}

fn rotary_swing() -> SwingUp {
    SwingUp::rotary(&RotaryParams::printed())
}

/// Balanced within the deadline, inside the travel limit, within ±10 V, settled at the centre.
fn assert_cart_acceptance(name: &str, o: &Outcome) {
    o.print(name);
    let at = o.balanced_at_s.unwrap_or(f64::INFINITY);
    assert!(at < DEADLINE_S, "{name}: not balanced within 10 s");
    let rail = CartParams::document_000().rail_limit_m;
    assert!(
        !o.beyond_limit && o.peak_position < rail,
        "{name}: left the rail"
    );
    assert!(o.peak_command <= U_MAX, "{name}: |u| = {}", o.peak_command);
    assert!(o.final_state[0].abs() < 0.01, "{name}: {:?}", o.final_state);
}

fn assert_rotary_acceptance(name: &str, o: &Outcome) {
    o.print(name);
    let at = o.balanced_at_s.unwrap_or(f64::INFINITY);
    assert!(at < DEADLINE_S, "{name}: not balanced within 10 s");
    let limit = plant::RotarySpec::default().arm_limit_rad;
    assert!(
        !o.beyond_limit && o.peak_position < limit,
        "{name}: arm limit"
    );
    assert!(o.peak_command <= U_MAX, "{name}: |u| = {}", o.peak_command);
    assert!(o.final_state[0].abs() < 0.05, "{name}: {:?}", o.final_state);
}

/// Initial offsets from hanging down, rad (0: exactly at the bottom, at rest).
const OFFSETS: [f64; 11] = [
    0.01, -0.01, 0.0, 0.001, -0.001, 0.1, -0.1, 0.5, -0.5, 1.0, -1.0,
];

#[test]
fn cart_swings_up_and_balances_within_10_s() {
    let o = run(
        cart_plant(CartParams::document_000(), 0.01),
        cart_swing(),
        CART_DLQR,
        IDEAL,
    );
    assert_cart_acceptance("cart, φ₀ = π + 0.01", &o);
    assert_eq!(o.catches, 1, "one catch, never lost");
    // Golden figures of this tuning (4 s, 0.19 m): a retune that gets much slower or wider
    // should be a conscious change.
    let at = o.balanced_at_s.unwrap_or(f64::INFINITY);
    assert!(
        at < 4.5 && o.peak_position < 0.25,
        "{at} s, {} m",
        o.peak_position
    );
}

#[test]
fn rotary_swings_up_and_balances_within_10_s() {
    let o = run(
        rotary_plant(RotaryParams::printed(), 0.01),
        rotary_swing(),
        ROTARY_LQR,
        IDEAL,
    );
    assert_rotary_acceptance("rotary, α₀ = π + 0.01", &o);
    assert_eq!(o.catches, 1, "one catch, never lost");
    let at = o.balanced_at_s.unwrap_or(f64::INFINITY);
    assert!(
        at < 5.0 && o.peak_position < 2.0,
        "{at} s, {} rad",
        o.peak_position
    );
}

#[test]
fn cart_sweep_of_initial_offsets() {
    for offset in OFFSETS {
        let o = run(
            cart_plant(CartParams::document_000(), offset),
            cart_swing(),
            CART_DLQR,
            IDEAL,
        );
        assert_cart_acceptance(&format!("cart, offset {offset:+} rad"), &o);
    }
}

#[test]
fn rotary_sweep_of_initial_offsets() {
    for offset in OFFSETS {
        let o = run(
            rotary_plant(RotaryParams::printed(), offset),
            rotary_swing(),
            ROTARY_LQR,
            IDEAL,
        );
        assert_rotary_acceptance(&format!("rotary, offset {offset:+} rad"), &o);
    }
}

#[test]
fn both_swing_up_with_one_sample_of_command_delay() {
    let setup = Setup {
        delayed: true,
        ..IDEAL
    };
    for offset in [0.01, -0.01, 0.0, 0.3, -0.5] {
        let o = run(
            cart_plant(CartParams::document_000(), offset),
            cart_swing(),
            CART_DLQR,
            setup,
        );
        assert_cart_acceptance(&format!("cart, delayed, offset {offset:+}"), &o);
        let o = run(
            rotary_plant(RotaryParams::printed(), offset),
            rotary_swing(),
            ROTARY_LQR,
            setup,
        );
        assert_rotary_acceptance(&format!("rotary, delayed, offset {offset:+}"), &o);
    }
}

#[test]
fn both_swing_up_on_quantised_encoders_with_finite_differences() {
    for delayed in [false, true] {
        let setup = Setup {
            delayed,
            sensing: Sensing::Encoders,
        };
        for offset in [0.01, -0.01, 0.0, 0.3] {
            let o = run(
                cart_plant(CartParams::document_000(), offset),
                cart_swing(),
                CART_DLQR,
                setup,
            );
            assert_cart_acceptance(&format!("cart, encoders, delay {delayed}, {offset:+}"), &o);
            let o = run(
                rotary_plant(RotaryParams::printed(), offset),
                rotary_swing(),
                ROTARY_LQR,
                setup,
            );
            assert_rotary_acceptance(
                &format!("rotary, encoders, delay {delayed}, {offset:+}"),
                &o,
            );
        }
    }
}

#[test]
fn cart_swing_up_tolerates_servo_gain_error_bias_and_pivot_friction() {
    let nominal = CartParams::document_000();
    // (name, true parameters, true command offset in volt-equivalent)
    let cases = [
        (
            "servo gain ×1.3",
            CartParams {
                servo_gain: 1.3,
                ..nominal
            },
            0.0,
        ),
        (
            "servo gain ×0.7",
            CartParams {
                servo_gain: 0.7,
                ..nominal
            },
            0.0,
        ),
        ("velocity bias 30 mm/s", nominal, 0.03),
        (
            "pivot friction 0.2 /s",
            CartParams {
                pivot_friction_per_s: 0.2,
                ..nominal
            },
            0.0,
        ),
    ];
    for (name, params, command_bias) in cases {
        let plant =
            CartPlant::new(params, [0.0, 0.0, PI + 0.01, 0.0]).with_command_bias(command_bias);
        let o = run(Plant::Cart(plant), cart_swing(), CART_DLQR, IDEAL);
        o.print(&format!("cart, {name}"));
        let at = o.balanced_at_s.unwrap_or(f64::INFINITY);
        assert!(at < DEADLINE_S, "{name}: not balanced within 10 s");
        assert!(
            !o.beyond_limit && o.peak_position < 0.5,
            "{name}: left the rail"
        );
        // A bias leaves the proportional LQR a small offset: only the swing-up is checked here.
        assert!(o.final_state[0].abs() < 0.05, "{name}: {:?}", o.final_state);
    }
}

#[test]
fn cart_swing_up_of_a_rod_pendulum_configured_as_a_rod() {
    let params = CartParams {
        pendulum_model: PendulumModel::Rod,
        ..CartParams::document_000()
    };
    let o = run(
        cart_plant(params, 0.01),
        SwingUp::cart(&params),
        CART_DLQR,
        IDEAL,
    );
    assert_cart_acceptance("cart, rod pendulum", &o);
}

#[test]
fn rotary_swing_up_with_static_friction_of_the_arm() {
    // Document 001 measured a 1.83 V breakaway; the swing-up feeds it forward.
    let params = RotaryParams {
        breakaway_voltage_v: 1.83,
        ..RotaryParams::printed()
    };
    let o = run(
        rotary_plant(params, 0.01),
        SwingUp::rotary(&params),
        ROTARY_LQR,
        IDEAL,
    );
    o.print("rotary, 1.83 V static friction");
    let at = o.balanced_at_s.unwrap_or(f64::INFINITY);
    assert!(at < DEADLINE_S, "not balanced within 10 s");
    assert!(!o.beyond_limit && o.peak_position < 3.0);
    assert!(o.peak_command <= U_MAX);
}

#[test]
fn rotary_swing_up_tolerates_a_motor_constant_error() {
    // The plant's motor 30 % weaker or stronger than the model the swing-up was built from
    // (torque and back-EMF together, as K_t and K_m are one constant).
    let model = RotaryParams::printed();
    for factor in [0.7, 1.3] {
        let plant = RotaryParams {
            torque_per_volt: model.torque_per_volt * factor,
            back_emf_damping: model.back_emf_damping * factor,
            ..model
        };
        let o = run(rotary_plant(plant, 0.01), rotary_swing(), ROTARY_LQR, IDEAL);
        assert_rotary_acceptance(&format!("rotary, motor ×{factor}"), &o);
    }
}

/// The project's own DLQR at 10 ms on the design model (document weights), optionally on the
/// model with one sample of input delay (state `[x; u[k−1]]`).
fn project_dlqr(plant: &design::Plant, delayed: bool) -> Vec<f64> {
    let model = if delayed {
        design::discretize_with_delay(plant, SAMPLE_PERIOD_S, SAMPLE_PERIOD_S)
    } else {
        design::discretize(plant, SAMPLE_PERIOD_S)
    };
    let model = model.unwrap_or_else(|e| panic!("discretise: {e}"));
    let n = model.f.nrows();
    let mut q = design::DMatrix::zeros(n, n);
    q.view_mut((0, 0), (4, 4)).copy_from(&plant.default_q);
    let gain = design::dlqr(&model.f, &model.g, &q, &plant.default_r)
        .unwrap_or_else(|e| panic!("dlqr: {e}"));
    gain.k.iter().copied().collect()
}

#[test]
fn both_swing_up_into_the_project_dlqr_and_its_delay_aware_twin() {
    let cart_model = design::Plant::cart(CartParams::document_000())
        .unwrap_or_else(|e| panic!("cart model: {e}"));
    let rotary_model = design::Plant::rotary();
    let cart_gain = project_dlqr(&cart_model, false);
    // The project's DLQR reproduces document 000's printed gain.
    for (got, printed) in cart_gain.iter().zip(CART_DLQR) {
        assert!((got - printed).abs() < 1e-4, "{cart_gain:?}");
    }
    for delayed in [false, true] {
        let setup = Setup {
            delayed,
            sensing: Sensing::Exact,
        };
        let o = run(
            cart_plant(CartParams::document_000(), 0.01),
            cart_swing(),
            project_dlqr(&cart_model, delayed),
            setup,
        );
        assert_cart_acceptance(&format!("cart, project DLQR, delay-aware {delayed}"), &o);
        let o = run(
            rotary_plant(RotaryParams::printed(), 0.01),
            rotary_swing(),
            project_dlqr(&rotary_model, delayed),
            setup,
        );
        assert_rotary_acceptance(&format!("rotary, project DLQR, delay-aware {delayed}"), &o);
    }
}

#[test]
fn without_swing_up_the_balancing_law_alone_never_gets_up() {
    // The harness can fail: hand the hanging pendulum to the LQR from the start (hysteresis
    // forced into balance with a release angle beyond π, so it is never handed back).
    let never_release = controller::control::swing_up::Switch {
        catch_angle_rad: 3.2,
        catch_energy_band: 10.0,
        release_angle_rad: 3.3,
    };
    let cart = cart_swing().with_switch(never_release).unwrap();
    let o = run(
        cart_plant(CartParams::document_000(), 0.01),
        cart,
        CART_DLQR,
        IDEAL,
    );
    o.print("cart, LQR only");
    assert!(o.balanced_at_s.is_none());
    let rotary = rotary_swing().with_switch(never_release).unwrap();
    let o = run(
        rotary_plant(RotaryParams::printed(), 0.01),
        rotary,
        ROTARY_LQR,
        IDEAL,
    );
    o.print("rotary, LQR only");
    assert!(o.balanced_at_s.is_none());
}
