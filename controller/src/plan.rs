//! From the configuration to a ready-to-run controller: model, gains, estimator, scaling (pure).
//!
//! The gain is designed on the discrete model at the configured Ts, augmented with the command
//! in flight when the drive applies commands one sample late (cyclic synchronous velocity), and
//! with the integral of the position error when integral action is on. The estimator is the
//! steady-state Kalman filter of the same discrete model (or finite differences).

use design::Plant;
use nalgebra::{DMatrix, DVector};
use plant::RotaryModel;
use protocol::cia402::ModeOfOperation;
use protocol::od::Index;
use rig::{DriveMode, PlantKind};

use crate::control::estimator::{
    Bias, Estimator, FiniteDifference, Kalman, Layout, NonlinearPrediction, PlantModel,
};
use crate::control::law::{Gains, Law, Predictive, Relinearisation};

/// Everything the loop needs that follows from the configuration.
#[derive(Debug, Clone)]
pub struct Plan {
    /// The nominal plant model the design used.
    pub plant: Plant,
    /// Names of the plant states (telemetry columns).
    pub state_names: Vec<String>,
    /// Which state each measurement is.
    pub layout: Layout,
    /// State index of the position (cart x or arm θ) and of the pendulum angle.
    pub position_index: usize,
    pub angle_index: usize,
    /// The designed (or configured) gains.
    pub gains: Gains,
    /// The predictive law in front of the gains (`controller.law = "mpc"`), in its initial state.
    pub predictive: Option<Predictive>,
    /// The estimator, in its initial state.
    pub estimator: Estimator,
    /// Command saturation ±U_max.
    pub u_max: f64,
    /// Control period, in s.
    pub sample_period_s: f64,
    /// Samples between computing a command and the drive applying it (0 or 1).
    pub delay_steps: usize,
    /// Mode of operation configured in the drive.
    pub mode: ModeOfOperation,
    /// Object the RPDO's target maps (0x60FF target velocity or 0x2010 target voltage).
    pub target_object: Index,
    /// SI target per unit of u: the nominal servo gain K (m/s per V) or 1 (V per V).
    pub command_per_u: f64,
    /// Added to every balancing command: −b/K, cancelling the drive's known velocity-demand
    /// offset b (`controller.velocity_bias_m_s`); 0 without one.
    pub command_offset_u: f64,
    /// SI target per wire unit (µm/s → 1e-6, mV → 1e-3).
    pub target_per_unit: f64,
    /// Signs of the measured signals and the command (wiring).
    pub position_sign: f64,
    pub angle_sign: f64,
    pub command_sign: f64,
    /// Preset counts the controller writes to the encoders at boot (0x6003).
    pub preset_counts: [i32; 2],
    /// Swing up before balancing.
    pub swing_up: bool,
}

/// Why no plan could be made.
#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    #[error("controller.q has {got} weights: the {plant} plant has {want} states")]
    QLength {
        got: usize,
        want: usize,
        plant: &'static str,
    },
    #[error("controller.gain has {got} entries: the {plant} plant has {want} states")]
    GainLength {
        got: usize,
        want: usize,
        plant: &'static str,
    },
    #[error("design: {0}")]
    Design(#[from] design::DesignError),
}

impl Plan {
    /// A fresh control law with this plan's gains (and predictive part).
    pub fn law(&self) -> Law {
        let law = Law::new(
            self.gains.clone(),
            self.u_max,
            self.sample_period_s,
            self.position_index,
        );
        match &self.predictive {
            Some(p) => law.with_predictive(p.clone()),
            None => law,
        }
    }

    /// The wire value of an SI target (velocity in m/s or voltage in V), saturated to i32.
    pub fn target_to_wire(&self, target_si: f64) -> i32 {
        let raw = (target_si / self.target_per_unit).round();
        if raw.is_nan() {
            0
        } else {
            raw.clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32
        }
    }
}

/// Design the controller that `config` describes.
///
/// # Errors
/// Weights or a fixed gain of the wrong length, and design failures (unstabilisable, bad Q/R).
pub fn plan(config: &rig::Config) -> Result<Plan, PlanError> {
    let c = &config.controller;
    let ts = config.timing.sample_period_s;
    let (plant, layout, plant_name, default_q) = match config.plant.kind {
        PlantKind::Cart => {
            let plant = Plant::cart(config.plant.cart)?;
            (plant, Layout::CART, "cart", vec![1.0, 0.0, 1.0, 0.0])
        }
        PlantKind::Rotary => {
            let plant = match config.plant.rotary.model {
                RotaryModel::Printed => Plant::rotary(),
                RotaryModel::Physical => Plant::rotary_physical(config.plant.rotary.physical())?,
            };
            (plant, Layout::ROTARY, "rotary", vec![25.0, 25.0, 1.0, 1.0])
        }
    };
    let n = plant.a.nrows();
    let q_diag = if c.q.is_empty() {
        default_q
    } else {
        c.q.clone()
    };
    if q_diag.len() != n {
        return Err(PlanError::QLength {
            got: q_diag.len(),
            want: n,
            plant: plant_name,
        });
    }
    let (mode, target_object, command_per_u, delay_steps) =
        match (config.plant.kind, config.drive.mode) {
            (PlantKind::Rotary, _) | (_, DriveMode::Voltage) => (
                ModeOfOperation::VendorVoltage,
                protocol::od::TARGET_VOLTAGE,
                1.0,
                0,
            ),
            (PlantKind::Cart, DriveMode::ProfileVelocity) => (
                ModeOfOperation::ProfileVelocity,
                protocol::od::TARGET_VELOCITY,
                config.plant.cart.servo_gain,
                0,
            ),
            (PlantKind::Cart, DriveMode::CyclicSynchronousVelocity) => (
                ModeOfOperation::CyclicSynchronousVelocity,
                protocol::od::TARGET_VELOCITY,
                config.plant.cart.servo_gain,
                1,
            ),
        };

    let discrete = design::discretize(&plant, ts)?;
    let gains = if !c.gain.is_empty() {
        if c.gain.len() != n {
            return Err(PlanError::GainLength {
                got: c.gain.len(),
                want: n,
                plant: plant_name,
            });
        }
        Gains {
            state: DVector::from_vec(c.gain.clone()),
            delayed_input: None,
            integral: None,
        }
    } else {
        design_gains(
            &discrete,
            &q_diag,
            c.r,
            delay_steps,
            c.integral
                .then_some((layout.position[0], c.integral_weight, ts)),
        )?
    };

    let model = match config.plant.kind {
        PlantKind::Cart => PlantModel::Cart(config.plant.cart),
        PlantKind::Rotary => PlantModel::Rotary(config.plant.rotary.params()),
    };
    let predictive = match c.law {
        rig::Law::Lqr => None,
        rig::Law::Mpc => Some(predictive(
            &plant,
            ts,
            &q_diag,
            c,
            delay_steps,
            [layout.position[0], layout.position[1]],
            (config.plant.kind == PlantKind::Cart).then_some(&config.plant.cart),
            model,
        )?),
    };

    let estimator = match c.estimator {
        rig::Estimator::FiniteDifference => {
            Estimator::FiniteDifference(FiniteDifference::new(layout, n, ts))
        }
        rig::Estimator::Kalman => {
            let cat = &config.catalogue.scaling;
            let res = [
                cat.cart_encoder.si_per_count(),
                cat.pendulum_encoder.si_per_count(),
            ];
            // Measurement noise: uniform quantisation (res²/12) plus the configured Gaussian noise.
            let noise = [
                config.encoders.cart_noise_counts,
                config.encoders.pendulum_noise_counts,
            ];
            let rn = DMatrix::from_fn(2, 2, |i, j| {
                if i == j {
                    res[i] * res[i] * (1.0 / 12.0 + noise[i] * noise[i])
                } else {
                    0.0
                }
            });
            // Process noise: an unknown command disturbance through G, plus a little on every
            // state so that the filter never stops listening.
            let qn = &discrete.g * discrete.g.transpose() * PROCESS_NOISE_U2
                + DMatrix::identity(n, n) * 1e-12;
            // The pendulum encoder's reading of a still, upright pendulum is off by up to half
            // a count, and a constant tilt the law would hold the arm (cart) off its reference
            // against: a bias state takes it (see `Kalman::design`).
            let drift = c.angle_bias_counts.unwrap_or(match config.plant.kind {
                PlantKind::Cart => 0.0,
                PlantKind::Rotary => ROTARY_ANGLE_BIAS_COUNTS,
            });
            let bias = [
                None,
                (drift > 0.0).then_some(Bias {
                    unit: res[1],
                    variance_per_sample: drift * drift,
                }),
            ];
            let filter = Kalman::design(&discrete.f, &discrete.g, &discrete.c, &qn, &rn, &bias)?;
            if c.nonlinear_prediction {
                let prediction = NonlinearPrediction::new(model, ts);
                Estimator::Kalman(filter.with_nonlinear_prediction(prediction).ok_or_else(
                    || design::DesignError::Dimension {
                        what: "nonlinear prediction: plant states".to_string(),
                        expected_rows: plant::STATE_DIM,
                        expected_cols: 1,
                        rows: n,
                        cols: 1,
                    },
                )?)
            } else {
                Estimator::Kalman(filter)
            }
        }
    };
    let scaling = &config.catalogue.scaling;
    let initial_angle = config.scenario.initial_angle_deg.to_radians();
    let preset_counts = [
        clamp_i32(
            scaling
                .cart_encoder
                .floor_counts(config.scenario.initial_position),
        ),
        clamp_i32(scaling.pendulum_encoder.floor_counts(initial_angle)),
    ];
    Ok(Plan {
        state_names: plant.state_names.clone(),
        plant,
        layout,
        position_index: layout.position[0],
        angle_index: layout.position[1],
        gains,
        predictive,
        estimator,
        u_max: c.u_max,
        sample_period_s: ts,
        delay_steps,
        mode,
        target_object,
        command_per_u,
        command_offset_u: -(c.velocity_bias_m_s / command_per_u),
        target_per_unit: scaling.drive_target_per_unit,
        position_sign: c.position_sign,
        angle_sign: c.angle_sign,
        command_sign: c.command_sign,
        preset_counts,
        swing_up: c.swing_up,
    })
}

/// Variance of the command disturbance the Kalman filter assumes, in (volt-equivalent)².
const PROCESS_NOISE_U2: f64 = 0.05 * 0.05;

/// The rotary plant's default `controller.angle_bias_counts`: without a bias state its arm
/// rests up to k_α/k_θ · ½ count = 18.2 · 0.77 mrad = 14 mrad off its reference.
const ROTARY_ANGLE_BIAS_COUNTS: f64 = 0.3;

fn clamp_i32(v: i64) -> i32 {
    v.clamp(i64::from(i32::MIN), i64::from(i32::MAX)) as i32
}

/// DLQR on the discrete model, augmented with the command in flight (`delay_steps` = 1) and the
/// integral of the position error (`integral` = (state index, weight, Ts)).
fn design_gains(
    discrete: &design::Discrete,
    q_diag: &[f64],
    r: f64,
    delay_steps: usize,
    integral: Option<(usize, f64, f64)>,
) -> Result<Gains, design::DesignError> {
    let n = discrete.f.nrows();
    let model = discrete.with_input_delay(delay_steps);
    let m = model.f.nrows();
    let size = m + usize::from(integral.is_some());
    let mut q = DMatrix::zeros(size, size);
    for (i, w) in q_diag.iter().enumerate() {
        q[(i, i)] = *w;
    }
    let rm = DMatrix::from_element(1, 1, r);
    let k = match integral {
        None => design::dlqr(&model.f, &model.g, &q, &rm)?.k,
        Some((pos, weight, ts)) => {
            q[(m, m)] = weight;
            let mut c_int = DMatrix::zeros(1, m);
            c_int[(0, pos)] = 1.0;
            design::dlqi(&model.f, &model.g, &c_int, ts, &q, &rm)?.k
        }
    };
    let k = k.row(0).transpose();
    Ok(Gains {
        state: k.rows(0, n).into_owned(),
        delayed_input: (delay_steps == 1).then(|| k[n]),
        // dlqi integrates r − x; the law integrates x − r: the same gain with the other sign.
        integral: integral.map(|_| -k[m]),
    })
}

/// The predictive law over the model the gains were designed on, in the law's coordinates:
/// `[x − x_ref; u_prev (delay_steps = 1); z (integral action)]` with `z⁺ = z + Ts·(x_p − r)`,
/// p = the position (the constrained state too), the LQR's weights, and the configured limits;
/// `indices` are the position's and the pendulum angle's, `servo` the cart's servo (None: the
/// rotary plant), `model` the plant's nonlinear model (`controller.mpc.relinearise`).
#[allow(clippy::too_many_arguments)]
fn predictive(
    plant: &Plant,
    ts: f64,
    q_diag: &[f64],
    c: &rig::ControllerConfig,
    delay_steps: usize,
    indices: [usize; 2],
    servo: Option<&plant::CartParams>,
    model: PlantModel,
) -> Result<Predictive, design::DesignError> {
    let mpc = &c.mpc;
    // The cart's pendulum row linearised about |φ| = φ₀ instead of upright: gravity's
    // sin φ₀/φ₀ and the cart acceleration's cos φ₀ (the rotary plant keeps its one model).
    let mut angles = vec![0.0];
    if servo.is_some() {
        angles.extend(mpc.schedule_deg.iter().map(|d| d.to_radians()));
    }
    let mut programs = Vec::with_capacity(angles.len());
    for &angle in &angles {
        let mut scaled = plant.clone();
        if angle != 0.0 {
            let (sin, cos) = f64::sin_cos(angle);
            scaled.a[(3, 2)] *= sin / angle;
            scaled.a[(3, 1)] *= cos;
            scaled.b[(3, 0)] *= cos;
        }
        let discrete = design::discretize(&scaled, ts)?;
        programs.push((
            angle,
            program(&discrete, q_diag, c, delay_steps, indices[0], servo)?,
        ));
    }
    let stage_samples = programs[0].1.spec().stage_samples();
    let predictive = Predictive::new(
        programs,
        plant.a.nrows(),
        indices[1],
        delay_steps == 1,
        c.integral,
        mpc.fail_every,
    );
    Ok(if mpc.relinearise {
        predictive.relinearised(Relinearisation::new(
            NonlinearPrediction::new(model.smooth(), ts),
            stage_samples,
            indices[0],
            ts,
        ))
    } else {
        predictive
    })
}

/// The program of one linearisation (see [`predictive`]).
fn program(
    discrete: &design::Discrete,
    q_diag: &[f64],
    c: &rig::ControllerConfig,
    delay_steps: usize,
    position: usize,
    servo: Option<&plant::CartParams>,
) -> Result<design::Mpc, design::DesignError> {
    let n = discrete.f.nrows();
    let model = discrete.with_input_delay(delay_steps);
    let m = model.f.nrows();
    let size = m + usize::from(c.integral);
    let mut f = DMatrix::zeros(size, size);
    f.view_mut((0, 0), (m, m)).copy_from(&model.f);
    let mut g = DMatrix::zeros(size, 1);
    g.view_mut((0, 0), (m, 1)).copy_from(&model.g);
    let mut q = DMatrix::zeros(size, size);
    for (i, w) in q_diag.iter().enumerate() {
        q[(i, i)] = *w;
    }
    if c.integral {
        f[(m, position)] = discrete.ts;
        f[(m, m)] = 1.0;
        q[(m, m)] = c.integral_weight;
    }
    let mpc = &c.mpc;
    let mut u_max = c.u_max;
    let mut limits = vec![design::StateLimit::on_state(
        size,
        position,
        mpc.position_limit_or(c.soft_limit),
    )];
    if let Some(servo) = servo.filter(|_| mpc.servo_limits) {
        // Inside these the servo is the first-order lag of the model: its velocity reference
        // K·u is not clipped, nor its acceleration (K·u_prev − ẋ)/T while u_prev is in flight.
        u_max = u_max.min(servo.velocity_limit_m_s / servo.servo_gain.abs());
        if delay_steps == 1 {
            let mut coefficients = vec![0.0; size];
            coefficients[1] = -1.0;
            coefficients[n] = servo.servo_gain;
            limits.push(design::StateLimit {
                coefficients,
                limit: servo.acceleration_limit_m_s2 * servo.servo_time_constant_s,
            });
        }
    }
    let spec = design::MpcSpec {
        horizon: mpc.horizon,
        block: mpc.block_samples,
        fine_stages: mpc.fine_stages,
        u_max,
        rate_limit: mpc.rate_limit_per_s.map(|r| r * discrete.ts),
        limits,
        slack_weight: mpc.slack_weight,
        max_iterations: mpc.max_iterations,
        trajectory_models: mpc.relinearise,
    };
    design::Mpc::new(&f, &g, &q, c.r, spec)
}
