//! The emulated truth against the controller's model: `[truth]` reaches the physics the
//! emulators run, through the whole simulated rig, and never the design.

use protocol::plant_link::{PlantState, flags};

/// A rig whose servo is slower and weaker than document 000's, released 3° from upright.
const SLOW_WEAK_SERVO: &str = "
[truth.cart]
servo_time_constant_s = 0.025
servo_gain = 0.8

[scenario]
duration_s = 2.0
initial_angle_deg = 3.0
steps = []
";

/// The servo's time constant and gain, in s and (m/s) per volt-equivalent, fitted to the
/// recorded ground truth: the exact discretisation of `T·v̇ + v = K·u` over one physics step,
/// `v⁺ = a·v + b·u` with `a = e^(−h/T)`, `b = K·(1 − a)`, by least squares over every step
/// the drive did not saturate. Also the number of steps used.
fn fitted_servo(truth: &[PlantState], step_s: f64) -> (f64, f64, usize) {
    let (mut vv, mut vu, mut uu, mut nv, mut nu) = (0.0, 0.0, 0.0, 0.0, 0.0);
    let mut used = 0;
    for pair in truth.windows(2) {
        let (before, after) = (&pair[0], &pair[1]);
        let one_step = ((after.time_s - before.time_s) - step_s).abs() < 1e-9;
        let held = before.velocity[0] == 0.0 && after.velocity[0] == 0.0;
        if !one_step || held || after.flags & flags::SATURATED != 0 {
            continue;
        }
        // The command a state carries is the one held over the step that led to it.
        let (v, u, next) = (
            before.velocity[0],
            f64::from(after.command),
            after.velocity[0],
        );
        vv += v * v;
        vu += v * u;
        uu += u * u;
        nv += next * v;
        nu += next * u;
        used += 1;
    }
    let det = vv * uu - vu * vu;
    let a = (nv * uu - nu * vu) / det;
    let b = (vv * nu - vu * nv) / det;
    (-step_s / a.ln(), b / (1.0 - a), used)
}

fn run(config: &rig::Config) -> (f64, f64, usize) {
    let outcome = sim::run(config, &sim::SimOptions::default()).expect("the rig runs");
    assert!(
        outcome.rows.len() > 150,
        "balanced for {} cycles only",
        outcome.rows.len()
    );
    let truth: Vec<PlantState> = outcome.truth.iter().map(|(_, s)| *s).collect();
    fitted_servo(&truth, 1.0 / config.drive.physics_rate_hz)
}

#[test]
fn the_truth_reaches_the_physics_and_not_the_design() {
    let config = rig::Config::from_toml_str(SLOW_WEAK_SERVO).expect("valid");
    // The design sees document 000's model: the gains are the default configuration's.
    let plan = controller::plan::plan(&config).expect("plan");
    let nominal = controller::plan::plan(&rig::Config::default()).expect("plan");
    assert_eq!(plan.gains, nominal.gains);
    assert_eq!(
        (&plan.plant.a, &plan.plant.b),
        (&nominal.plant.a, &nominal.plant.b)
    );
    assert_eq!(
        plan.command_per_u, 1.0,
        "demands converted with the model's K"
    );

    // The emulated servo is the truth's: 25 ms and 0.8 within 2 %.
    let (t, k, used) = run(&config);
    eprintln!("fitted on {used} steps: T = {t:.6} s, K = {k:.6}");
    assert!(used > 1000, "only {used} steps to fit");
    assert!((t / 0.025 - 1.0).abs() < 0.02, "T = {t}");
    assert!((k / 0.8 - 1.0).abs() < 0.02, "K = {k}");

    // The same fit on the rig without [truth] finds the model's 10 ms and 1: it tells them apart.
    let mut default = config.clone();
    default.truth = rig::TruthConfig::default();
    let (t, k, _) = run(&default);
    assert!((t / 0.01 - 1.0).abs() < 0.02, "T = {t}");
    assert!((k - 1.0).abs() < 0.02, "K = {k}");
}
