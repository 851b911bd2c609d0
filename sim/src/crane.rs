//! Crane mode: the pendulum hanging below the cart as a gantry crane's load. Move the cart to a
//! target and leave the load still, four ways side by side: a plain trapezoidal velocity move,
//! the same move through a zero-vibration (ZV) input shaper, the LQR about the hanging
//! equilibrium and the MPC over the same model with the rail and the servo's limits.
//!
//! The runs use the emulated rig's physics (`plant::CartPlant`: the nonlinear pendulum, the
//! servo's lag with its velocity and acceleration limits, 1 kHz steps) with the controller's
//! sampling: a command every Ts that acts one sample later, as in cyclic synchronous mode. The
//! feedback laws see the true state (no estimator, no bus): the comparison is between the
//! ways of moving, not of measuring. Pure: no clock, no I/O.

use std::f64::consts::PI;

use design::{DMatrix, DVector, Mpc, MpcSpec, Plant, Solve, StateLimit};
use serde::Serialize;

use crate::study::StudyError;

/// Options of the crane study.
#[derive(Debug, Clone, PartialEq)]
pub struct CraneOptions {
    /// Where the cart goes, in m from its start.
    pub target_m: f64,
    /// Time the open-loop moves take, shaper included, in s.
    pub move_s: f64,
    /// Simulated time of every run, in s.
    pub duration_s: f64,
    /// "Arrived": within this of the target from then on, in m.
    pub tolerance_m: f64,
    /// Diagonal of Q for the hanging LQR and the MPC: [x, ẋ, ψ, ψ̇] (ψ the swing from hanging).
    pub q: [f64; 4],
    /// Input weight R.
    pub r: f64,
    /// The MPC's horizon (stages), samples per stage after the first ten.
    pub horizon: usize,
    pub block_samples: usize,
}

impl Default for CraneOptions {
    fn default() -> Self {
        CraneOptions {
            target_m: 0.3,
            move_s: 2.0,
            duration_s: 6.0,
            tolerance_m: 1e-3,
            q: [100.0, 5.0, 20.0, 0.0],
            r: 1.0,
            horizon: 30,
            block_samples: 5,
        }
    }
}

/// One sample of a run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CranePoint {
    pub t: f64,
    /// Cart position, in m.
    pub position: f64,
    /// Swing of the load from hanging, in rad.
    pub swing: f64,
    /// Command sent this sample, volt-equivalent.
    pub u: f64,
}

/// The figures of one way of moving.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CraneRow {
    pub name: &'static str,
    /// From the start until the cart stays within the tolerance of the target (None: never).
    pub time_to_target_s: Option<f64>,
    /// Largest |swing| after the move ends (the later of the arrival and the end of the
    /// open-loop profile), in degrees.
    pub residual_sway_deg: f64,
    /// Largest |command|, volt-equivalent.
    pub peak_command: f64,
    /// Largest |cart position|, in m.
    pub peak_travel_m: f64,
    /// Predictive law: solves that failed or hit their cap (the LQR command ran instead).
    pub fallbacks: Option<usize>,
    #[serde(skip)]
    pub points: Vec<CranePoint>,
}

/// The cart's linear model about the hanging equilibrium, ψ = φ − π: the pendulum row of the
/// upright model with gravity's and the cart's coupling's signs turned over.
///
/// # Errors
/// The plant parameters are invalid.
pub fn hanging_model(params: plant::CartParams) -> Result<Plant, design::DesignError> {
    let mut p = Plant::cart(params)?;
    p.a[(3, 1)] = -p.a[(3, 1)];
    p.a[(3, 2)] = -p.a[(3, 2)];
    p.b[(3, 0)] = -p.b[(3, 0)];
    Ok(p)
}

/// Position of the trapezoidal move of `distance` in `duration` s at time t: accelerate over
/// the first quarter, cruise, decelerate over the last quarter.
pub fn trapezoid(distance: f64, duration: f64, t: f64) -> f64 {
    let ramp = duration / 4.0;
    let v = distance / (duration - ramp);
    let a = v / ramp;
    if t <= 0.0 {
        0.0
    } else if t < ramp {
        0.5 * a * t * t
    } else if t < duration - ramp {
        0.5 * a * ramp * ramp + v * (t - ramp)
    } else if t < duration {
        let left = duration - t;
        distance - 0.5 * a * left * left
    } else {
        distance
    }
}

/// The zero-vibration shaper of an undamped mode of `omega_rad_s`: two impulses of ½, half a
/// period apart (their delay in s).
pub fn zv_delay_s(omega_rad_s: f64) -> f64 {
    PI / omega_rad_s
}

/// `profile` through the ZV shaper of `omega_rad_s`: `½·p(t) + ½·p(t − π/ω)`.
pub fn zv_shaped(profile: impl Fn(f64) -> f64, omega_rad_s: f64, t: f64) -> f64 {
    0.5 * profile(t) + 0.5 * profile(t - zv_delay_s(omega_rad_s))
}

/// How a run chooses its command.
enum Mover {
    /// Velocity commands following a position profile, open loop; it ends at the given time.
    Profile(Box<dyn Fn(f64) -> f64>, f64),
    /// State feedback `u = −k·(ξ − ξ_ref)` clamped to ±u_max.
    Lqr(DVector<f64>),
    /// The predictive law with the LQR as its fallback.
    Mpc(Box<Mpc>, DVector<f64>),
}

/// Run one way of moving on the nonlinear plant.
fn run(
    name: &'static str,
    params: plant::CartParams,
    ts: f64,
    options: &CraneOptions,
    mut mover: Mover,
) -> CraneRow {
    let h = 1e-3;
    let substeps = (ts / h).round().max(1.0) as usize;
    let mut cart = plant::CartPlant::new(params, [0.0, 0.0, PI, 0.0]);
    let samples = (options.duration_s / ts).round() as usize;
    let u_max = params.command_limit;
    let mut in_flight = 0.0;
    let mut points = Vec::with_capacity(samples);
    let mut fallbacks = 0;
    let mut xi = DVector::zeros(5);
    for k in 0..samples {
        let t = k as f64 * ts;
        let s = cart.state();
        let swing = plant_swing(s[2]);
        xi.copy_from_slice(&[s[0] - options.target_m, s[1], swing, s[3], in_flight]);
        let u = match &mut mover {
            Mover::Profile(p, _) => (p(t + ts) - p(t)) / ts / params.servo_gain,
            Mover::Lqr(k) => -k.dot(&xi),
            Mover::Mpc(mpc, k) => match mpc.solve(&xi, in_flight, &[options.target_m]) {
                Solve::Solved { u, .. } => u,
                _ => {
                    fallbacks += 1;
                    -k.dot(&xi)
                }
            },
        }
        .clamp(-u_max, u_max);
        points.push(CranePoint {
            t,
            position: s[0],
            swing,
            u,
        });
        for _ in 0..substeps {
            cart.step(in_flight, ts / substeps as f64);
        }
        in_flight = u;
    }
    let profile_end = match &mover {
        Mover::Profile(_, end) => *end,
        _ => 0.0,
    };
    let outside = points
        .iter()
        .rposition(|p| (p.position - options.target_m).abs() > options.tolerance_m);
    let time_to_target_s = match outside {
        None => Some(0.0),
        Some(i) if i + 1 < points.len() => Some(points[i + 1].t),
        Some(_) => None,
    };
    let end = time_to_target_s.map_or(f64::INFINITY, |t| t.max(profile_end));
    let residual_sway_deg = points
        .iter()
        .filter(|p| p.t >= end)
        .map(|p| p.swing.abs())
        .fold(0.0, f64::max)
        .to_degrees();
    CraneRow {
        name,
        time_to_target_s,
        residual_sway_deg: if end.is_finite() {
            residual_sway_deg
        } else {
            f64::NAN
        },
        peak_command: points.iter().map(|p| p.u.abs()).fold(0.0, f64::max),
        peak_travel_m: points.iter().map(|p| p.position.abs()).fold(0.0, f64::max),
        fallbacks: matches!(mover, Mover::Mpc(..)).then_some(fallbacks),
        points,
    }
}

/// The swing from hanging of the angle φ from upright, wrapped to ±π.
fn plant_swing(phi: f64) -> f64 {
    phi.rem_euclid(2.0 * PI) - PI
}

/// The crane study on the cart of `base` (`plant.cart`, `timing.sample_period_s`,
/// `controller.soft_limit` as the travel the MPC keeps to).
///
/// # Errors
/// Bad options, or a design failure of the hanging model.
pub fn crane(base: &rig::Config, options: &CraneOptions) -> Result<Vec<CraneRow>, StudyError> {
    let bad =
        |what: &str, v: f64, want: &str| Err(StudyError::Parameter(format!("{what} {v}: {want}")));
    if !(options.target_m.is_finite() && options.target_m.abs() < base.controller.soft_limit) {
        return bad(
            "--target",
            options.target_m,
            "must be a finite distance inside the soft limit",
        );
    }
    if !(options.q.iter().all(|w| w.is_finite() && *w >= 0.0)
        && options.r.is_finite()
        && options.r > 0.0)
    {
        return Err(StudyError::Parameter(format!(
            "--q {:?} --r {}: weights must be finite, Q's ≥ 0 and R > 0",
            options.q, options.r
        )));
    }
    if !(options.move_s.is_finite() && options.move_s > 0.0) {
        return bad("--move-time", options.move_s, "must be a finite time > 0 s");
    }
    if !(options.duration_s.is_finite() && options.duration_s > options.move_s + 1.0) {
        return bad(
            "--duration",
            options.duration_s,
            "must exceed the move time by 1 s",
        );
    }
    let params = base.plant.cart;
    let ts = base.timing.sample_period_s;
    let omega = (params.gravity_m_s2 / params.equivalent_length_m()).sqrt();
    let shaped_base = options.move_s - zv_delay_s(omega);
    if shaped_base <= 4.0 * ts {
        return bad(
            "--move-time",
            options.move_s,
            "must exceed the shaper's half period by four samples",
        );
    }
    let distance = options.target_m;
    let plain_s = shaped_base;
    let mut rows = vec![
        run(
            "trapezoid",
            params,
            ts,
            options,
            Mover::Profile(Box::new(move |t| trapezoid(distance, plain_s, t)), plain_s),
        ),
        run(
            "ZV-shaped trapezoid",
            params,
            ts,
            options,
            Mover::Profile(
                Box::new(move |t| zv_shaped(|t| trapezoid(distance, plain_s, t), omega, t)),
                options.move_s,
            ),
        ),
    ];

    let model = design::discretize(&hanging_model(params)?, ts)?.with_input_delay(1);
    let mut q = DMatrix::zeros(5, 5);
    for (i, w) in options.q.iter().enumerate() {
        q[(i, i)] = *w;
    }
    let rm = DMatrix::from_element(1, 1, options.r);
    let k = design::dlqr(&model.f, &model.g, &q, &rm)?
        .k
        .row(0)
        .transpose();
    rows.push(run(
        "LQR (hanging)",
        params,
        ts,
        options,
        Mover::Lqr(k.clone()),
    ));

    let mut acceleration = vec![0.0; 5];
    acceleration[1] = -1.0;
    acceleration[4] = params.servo_gain;
    let spec = MpcSpec {
        horizon: options.horizon,
        block: options.block_samples,
        fine_stages: 10,
        u_max: params
            .command_limit
            .min(params.velocity_limit_m_s / params.servo_gain.abs()),
        rate_limit: None,
        limits: vec![
            StateLimit::on_state(5, 0, base.controller.soft_limit),
            StateLimit {
                coefficients: acceleration,
                limit: params.acceleration_limit_m_s2 * params.servo_time_constant_s,
            },
        ],
        slack_weight: 1e6,
        max_iterations: 50,
        trajectory_models: false,
    };
    let mpc = Mpc::new(&model.f, &model.g, &q, options.r, spec)?;
    rows.push(run(
        "MPC (hanging)",
        params,
        ts,
        options,
        Mover::Mpc(Box::new(mpc), k),
    ));
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The residual swing amplitude of the linear undamped pendulum ψ̈ = −ω²ψ + a/l after the
    /// cart follows `position` exactly (its acceleration by central differences).
    fn residual_amplitude(position: impl Fn(f64) -> f64, omega: f64, l: f64, end: f64) -> f64 {
        let h = 1e-4;
        let (mut psi, mut rate) = (0.0f64, 0.0f64);
        let mut t = 0.0;
        let mut amplitude: f64 = 0.0;
        while t < end + 3.0 {
            let a = (position(t + h) - 2.0 * position(t) + position(t - h)) / (h * h);
            // Semi-implicit Euler keeps the undamped oscillator's energy.
            rate += (-omega * omega * psi + a / l) * h;
            psi += rate * h;
            t += h;
            if t > end {
                amplitude = amplitude.max((psi * psi + (rate / omega).powi(2)).sqrt());
            }
        }
        amplitude
    }

    #[test]
    fn the_zv_shaper_leaves_no_residual_sway_at_the_nominal_frequency() {
        let (l, omega) = (0.225, (9.81f64 / 0.225).sqrt());
        let plain = |t| trapezoid(0.3, 1.5, t);
        let unshaped = residual_amplitude(plain, omega, l, 1.5);
        let shaped = residual_amplitude(
            |t| zv_shaped(plain, omega, t),
            omega,
            l,
            1.5 + zv_delay_s(omega),
        );
        assert!(
            unshaped > 1f64.to_radians(),
            "the plain move must sway: {unshaped} rad"
        );
        assert!(
            shaped < 0.01 * unshaped,
            "ZV residual {shaped} rad against {unshaped} rad unshaped"
        );
    }

    #[test]
    fn the_mpc_row_moves_in_two_seconds_and_leaves_the_load_still() {
        let rows = crane(&rig::Config::default(), &CraneOptions::default()).unwrap();
        let mpc = rows.iter().find(|r| r.name == "MPC (hanging)").unwrap();
        let t = mpc.time_to_target_s.expect("the MPC arrives");
        assert!(t <= 2.0, "time to within 1 mm: {t} s");
        assert!(
            mpc.residual_sway_deg <= 0.5,
            "residual sway {}°",
            mpc.residual_sway_deg
        );
        assert!(mpc.peak_travel_m <= 0.45 && mpc.peak_command <= 10.0);
        assert_eq!(mpc.fallbacks, Some(0));
    }
}
