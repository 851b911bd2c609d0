//! The shared TOML configuration of the pendulum rig.
//!
//! One file configures all three programs (controller, drive emulator, encoder emulator): the
//! buses, the CANopen catalogue (node IDs, COB-IDs, PDO mappings, scaling), the loop timing, the
//! plant, the emulated devices, the controller and the simulation scenario. Every section and
//! every field has a default; the defaults reproduce source document 000 (cart pendulum on a
//! velocity-servoed linear motor, Ts = 10 ms). A program reads the sections it needs and
//! ignores the rest, so the same file serves the whole rig.
//!
//! The plant tables are the `plant` crate's parameter types. `[plant]` is the controller's
//! nominal model; `[truth]` says where the emulated rig differs from it, and
//! [`Config::true_plant`] / [`Config::simulator`] resolve the two into what the emulators run.
//!
//! This crate parses, validates and resolves; its only I/O is [`Config::load`] reading the one
//! file a program was given with `--config`.

use std::fmt;

use serde::{Deserialize, Serialize};

/// The default configuration file, as shipped (document 000 on the emulators).
pub const DEFAULT_TOML: &str = include_str!("../../../config/default.toml");

/// The whole rig configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    pub bus: BusConfig,
    /// Node IDs, COB-IDs, PDO mappings and wire scaling. Its SYNC period and heartbeat times
    /// follow `[timing]`, which is where to set them.
    pub catalogue: protocol::catalogue::Catalogue,
    /// What each node is expected to be, and its device description.
    pub devices: DevicesConfig,
    pub timing: TimingConfig,
    pub plant: PlantConfig,
    pub truth: TruthConfig,
    pub drive: DriveConfig,
    pub encoders: EncoderConfig,
    pub controller: ControllerConfig,
    pub scenario: ScenarioConfig,
    pub identify: IdentifyConfig,
}

impl Default for Config {
    fn default() -> Self {
        let mut config = Config {
            bus: BusConfig::default(),
            catalogue: protocol::catalogue::Catalogue::default(),
            devices: DevicesConfig::default(),
            timing: TimingConfig::default(),
            plant: PlantConfig::default(),
            truth: TruthConfig::default(),
            drive: DriveConfig::default(),
            encoders: EncoderConfig::default(),
            controller: ControllerConfig::default(),
            scenario: ScenarioConfig::default(),
            identify: IdentifyConfig::default(),
        };
        // The defaults agree by construction.
        let _ = config.sync_catalogue_timing();
        config
    }
}

/// Interfaces and bit rates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BusConfig {
    /// Control bus interface (what a real deployment carries).
    pub control: String,
    /// Plant link interface (emulation only, CAN FD): ground truth from the drive emulator.
    pub plant_link: String,
    /// Control bus bit rate in bit/s (frame timing of the simulated bus, bus-load figures).
    pub bitrate: u32,
    /// Plant link data-phase bit rate in bit/s; 0 = ideal (no transmission time) in simulation.
    pub plant_link_bitrate: u32,
}

impl Default for BusConfig {
    fn default() -> Self {
        BusConfig {
            control: "vcan0".into(),
            plant_link: "vcan1".into(),
            bitrate: 1_000_000,
            plant_link_bitrate: 0,
        }
    }
}

/// Loop and supervision timing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TimingConfig {
    /// Control period Ts = SYNC period, in seconds.
    pub sample_period_s: f64,
    /// Heartbeat producer period of every node, in ms (0x1017).
    pub heartbeat_period_ms: u16,
    /// Heartbeat consumer time, in ms (0x1016): a heartbeat older than this is a lost node.
    pub heartbeat_timeout_ms: u16,
    /// RPDO deadline of the drive, in sample periods (no command for this long: EMCY 0x8250).
    pub rpdo_timeout_periods: u32,
    /// How long the controller waits for every node's boot-up or heartbeat, in ms.
    pub boot_timeout_ms: u32,
    /// Timeout of one SDO transfer, in ms.
    pub sdo_timeout_ms: u32,
    /// How long the controller gives the drive, once the nodes are started, to reach operation
    /// enabled, in ms; then it quick-stops the drive and ends the run.
    pub enable_timeout_ms: u32,
    /// Put the SYNC grid half a period off the whole multiples of Ts of the controller's clock
    /// instead of one period after the loop starts: controllers that share a clock (several
    /// rigs on one simulated bus) then all sample at the same instants, and the heartbeat
    /// timers, which start with the nodes on a whole multiple, fire between the SYNC bursts.
    pub sync_on_clock_grid: bool,
}

impl Default for TimingConfig {
    fn default() -> Self {
        TimingConfig {
            sample_period_s: 0.01,
            heartbeat_period_ms: 100,
            heartbeat_timeout_ms: 350,
            rpdo_timeout_periods: 3,
            boot_timeout_ms: 5000,
            sdo_timeout_ms: 200,
            enable_timeout_ms: 5000,
            sync_on_clock_grid: false,
        }
    }
}

impl TimingConfig {
    /// The RPDO deadline in ms (rounded up).
    pub fn rpdo_timeout_ms(&self) -> u32 {
        (self.rpdo_timeout_periods as f64 * self.sample_period_s * 1000.0).ceil() as u32
    }
}

/// Which lab system is on the rig.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum PlantKind {
    /// Document 000: pendulum on a cart driven by a velocity-servoed linear motor.
    #[default]
    Cart,
    /// Document 001: rotary (Furuta) pendulum, QNET, driven by motor voltage.
    Rotary,
}

/// The plant: the controller's nominal model, and the emulated truth wherever `[truth]` does
/// not say otherwise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct PlantConfig {
    pub kind: PlantKind,
    /// Document 000's cart pendulum.
    pub cart: plant::CartParams,
    /// Document 001's rotary (Furuta) pendulum.
    pub rotary: plant::RotarySpec,
}

/// What the emulated rig really is where it differs from the `[plant]` model (`[truth]`).
///
/// The emulators run the truth, the controller designs with the model, so that a controller
/// can be tried against a rig it was not told about. Every plant key is optional and defaults
/// to the model's value; the directions default to +1 (the rig counts and moves the way the
/// model's axes point).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TruthConfig {
    /// Counting direction of the cart (arm) encoder: 1 = counts rise with x (θ), −1 = they fall.
    pub cart_encoder_direction: i8,
    /// Counting direction of the pendulum encoder: 1 = counts rise with φ (α), −1 = they fall.
    pub pendulum_encoder_direction: i8,
    /// Direction of the drive against the rig's axis: −1 = a positive command moves the cart
    /// (arm) towards −x (−θ). The drive's own position and velocity actual values count the
    /// motor's way, so they keep the command's sign.
    pub drive_direction: i8,
    /// Document 000's cart.
    pub cart: CartTruth,
    /// Document 001's rotary pendulum.
    pub rotary: RotaryTruth,
}

impl Default for TruthConfig {
    fn default() -> Self {
        TruthConfig {
            cart_encoder_direction: 1,
            pendulum_encoder_direction: 1,
            drive_direction: 1,
            cart: CartTruth::default(),
            rotary: RotaryTruth::default(),
        }
    }
}

impl TruthConfig {
    /// Set one key, written as in the file below `[truth]`: `cart.servo_gain`, `0.8`.
    ///
    /// # Errors
    /// An unknown key or a value of the wrong type, named as `truth.KEY = VALUE`. The range
    /// is checked with the whole configuration ([`Config::validate`]).
    pub fn set(&mut self, key: &str, value: &str) -> Result<(), ConfigError> {
        let bad = |e: String| ConfigError(format!("truth.{key} = {value}: {}", one_line(&e)));
        let overlay: toml::Table =
            toml::from_str(&format!("{key} = {value}")).map_err(|e| bad(e.to_string()))?;
        let mut table = toml::Table::try_from(&*self).map_err(|e| bad(e.to_string()))?;
        merge_tables(&mut table, overlay);
        *self = table
            .try_into()
            .map_err(|e: toml::de::Error| bad(e.to_string()))?;
        Ok(())
    }
}

/// Put every value of `overlay` into `table`, table by table.
fn merge_tables(table: &mut toml::Table, overlay: toml::Table) {
    for (key, value) in overlay {
        match (table.get_mut(&key), value) {
            (Some(toml::Value::Table(inner)), toml::Value::Table(more)) => {
                merge_tables(inner, more);
            }
            (_, value) => {
                table.insert(key, value);
            }
        }
    }
}

/// The true cart where it differs from `[plant.cart]` (`[truth.cart]`); absent = the model's.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct CartTruth {
    /// Velocity servo time constant T, in s.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub servo_time_constant_s: Option<f64>,
    /// Velocity servo gain K, in (m/s) per volt-equivalent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub servo_gain: Option<f64>,
    /// Constant offset of the drive's velocity demand, in m/s (document 000's offset; the model
    /// has none): the servo follows `K·(u + b/K_model)`, so a drive of nominal gain moves this
    /// much faster than commanded.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub velocity_bias_m_s: Option<f64>,
    /// Pivot to centre of mass, in m (l).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub length_m: Option<f64>,
    /// Viscous pivot friction, in 1/s.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pivot_friction_per_s: Option<f64>,
}

impl CartTruth {
    /// The true cart: `model` with every given value in its place.
    pub fn apply(&self, model: &plant::CartParams) -> plant::CartParams {
        plant::CartParams {
            servo_time_constant_s: self
                .servo_time_constant_s
                .unwrap_or(model.servo_time_constant_s),
            servo_gain: self.servo_gain.unwrap_or(model.servo_gain),
            length_m: self.length_m.unwrap_or(model.length_m),
            pivot_friction_per_s: self
                .pivot_friction_per_s
                .unwrap_or(model.pivot_friction_per_s),
            ..*model
        }
    }

    /// The true servo's command offset, in volt-equivalent: the velocity bias over the model's
    /// gain, the gain the drive converts velocity demands with.
    pub fn command_bias(&self, model: &plant::CartParams) -> f64 {
        self.velocity_bias_m_s.unwrap_or(0.0) / model.servo_gain
    }
}

/// The true rotary pendulum where it differs from document 001's physical table
/// (`[truth.rotary]`); absent = the model's.
///
/// The values are read against the table; the model (printed or physical) moves by the
/// difference each makes to its lumped numbers ([`plant::RotaryParams::with_physical_change`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct RotaryTruth {
    /// K_m: back-EMF constant, in V·s/rad.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub back_emf_v_s_rad: Option<f64>,
    /// K_t: motor torque constant, in N·m/A.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub torque_constant_n_m_a: Option<f64>,
    /// B_r: viscous damping of the arm, in N·m·s/rad.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub arm_damping_n_m_s_rad: Option<f64>,
    /// J_eq: arm inertia about the motor axis, in kg·m².
    #[serde(skip_serializing_if = "Option::is_none")]
    pub arm_inertia_kg_m2: Option<f64>,
    /// J_p: pendulum inertia about its pivot, in kg·m².
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pendulum_inertia_kg_m2: Option<f64>,
    /// l_p: pendulum pivot to centre of mass, in m.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pendulum_com_m: Option<f64>,
    /// B_p: viscous damping of the pendulum, in N·m·s/rad.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pendulum_damping_n_m_s_rad: Option<f64>,
    /// Static friction breakaway voltage of the arm, in V.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub breakaway_voltage_v: Option<f64>,
}

impl RotaryTruth {
    /// The true physical table: `table` with every given value in its place.
    pub fn apply_to_table(&self, table: &plant::RotaryPhysical) -> plant::RotaryPhysical {
        plant::RotaryPhysical {
            back_emf_v_s_rad: self.back_emf_v_s_rad.unwrap_or(table.back_emf_v_s_rad),
            torque_constant_n_m_a: self
                .torque_constant_n_m_a
                .unwrap_or(table.torque_constant_n_m_a),
            arm_damping_n_m_s_rad: self
                .arm_damping_n_m_s_rad
                .unwrap_or(table.arm_damping_n_m_s_rad),
            arm_inertia_kg_m2: self.arm_inertia_kg_m2.unwrap_or(table.arm_inertia_kg_m2),
            pendulum_inertia_kg_m2: self
                .pendulum_inertia_kg_m2
                .unwrap_or(table.pendulum_inertia_kg_m2),
            pendulum_com_m: self.pendulum_com_m.unwrap_or(table.pendulum_com_m),
            pendulum_damping_n_m_s_rad: self
                .pendulum_damping_n_m_s_rad
                .unwrap_or(table.pendulum_damping_n_m_s_rad),
            ..*table
        }
    }

    /// The true rotary plant's lumped parameters: `model` moved by the table's changes.
    pub fn apply(&self, model: &plant::RotarySpec) -> plant::RotaryParams {
        let table = model.physical();
        let params = model
            .params()
            .with_physical_change(&table, &self.apply_to_table(&table));
        plant::RotaryParams {
            breakaway_voltage_v: self
                .breakaway_voltage_v
                .unwrap_or(params.breakaway_voltage_v),
            ..params
        }
    }
}

/// Drive operating mode requested by the controller (0x6060).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum DriveMode {
    /// Profile velocity (3): the target is applied on receipt.
    ProfileVelocity,
    /// Cyclic synchronous velocity (9): the target is applied at the next SYNC.
    #[default]
    CyclicSynchronousVelocity,
    /// Vendor voltage mode (−1): the rotary plant's motor voltage.
    Voltage,
}

/// How the emulated drive leaves the factory: its PDOs and heartbeat at power-on, before a
/// master configures it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum DriveFactory {
    /// The catalogue's mapping (controlword + target in RPDO1, statusword + velocity actual in
    /// TPDO1, position actual in TPDO2, all on SYNC) with RPDO deadline monitoring off.
    #[default]
    Catalogue,
    /// A vendor-typical mapping: controlword alone in RPDO1, target in RPDO2, statusword alone
    /// in TPDO1 sent on change (type 255), position and velocity actual in TPDO2 on a 10 ms
    /// event timer (type 254), no heartbeat. A master must remap it to balance.
    Vendor,
}

/// The emulated drive's non-idealities and its physics integration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DriveConfig {
    /// Mode of operation the controller configures (the rotary plant always uses `voltage`).
    pub mode: DriveMode,
    /// Physics integration rate (fixed-step RK4), in Hz.
    pub physics_rate_hz: f64,
    /// The true state goes out on the plant link after every this many physics steps (1 =
    /// every step). On SocketCAN the drive wakes at that rate rather than at the physics rate;
    /// a slow machine (a software-emulated VM) keeps up with 5 or 10. The encoders extrapolate
    /// the latest state to their sampling instant either way.
    pub plant_state_every: u32,
    /// Quick-stop deceleration (0x6085), in m/s².
    pub quick_stop_decel_m_s2: f64,
    /// Profile acceleration and deceleration (0x6083/0x6084), in m/s².
    pub profile_accel_m_s2: f64,
    /// The PDO mapping and heartbeat the drive has at power-on.
    pub factory: DriveFactory,
}

impl Default for DriveConfig {
    fn default() -> Self {
        DriveConfig {
            mode: DriveMode::CyclicSynchronousVelocity,
            physics_rate_hz: 1000.0,
            plant_state_every: 1,
            quick_stop_decel_m_s2: 20.0,
            profile_accel_m_s2: 1000.0,
            factory: DriveFactory::Catalogue,
        }
    }
}

/// Encoder non-idealities and scripted sensor faults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EncoderConfig {
    /// Gaussian noise on the cart position, in counts (standard deviation).
    pub cart_noise_counts: f64,
    /// Gaussian noise on the pendulum angle, in counts (standard deviation).
    pub pendulum_noise_counts: f64,
    /// How long before the SYNC the position is sampled, in µs.
    pub sample_latency_us: u32,
    /// Seed of the noise generator.
    pub seed: u64,
    /// Scripted faults.
    pub faults: Vec<SensorFault>,
}

impl Default for EncoderConfig {
    fn default() -> Self {
        EncoderConfig {
            cart_noise_counts: 0.0,
            pendulum_noise_counts: 0.0,
            sample_latency_us: 0,
            seed: 1,
            faults: Vec::new(),
        }
    }
}

/// Which encoder a fault applies to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EncoderRole {
    /// The cart (or arm) position encoder.
    Cart,
    /// The pendulum angle encoder.
    Pendulum,
}

/// A scripted sensor fault.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, tag = "kind", rename_all = "kebab-case")]
pub enum SensorFault {
    /// The position value freezes from `at_s` for `duration_s`.
    Stuck {
        encoder: EncoderRole,
        at_s: f64,
        duration_s: f64,
    },
    /// No TPDO is sent from `at_s` for `duration_s`.
    Silent {
        encoder: EncoderRole,
        at_s: f64,
        duration_s: f64,
    },
    /// The count jumps by `counts` at `at_s` (lost counts), and stays offset.
    Jump {
        encoder: EncoderRole,
        at_s: f64,
        counts: i64,
    },
}

/// State estimator of the controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Estimator {
    /// Steady-state Kalman filter on the discrete model including the previous input.
    #[default]
    Kalman,
    /// Finite differences of the measured positions (what the documents did).
    FiniteDifference,
}

/// The balancing law.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Law {
    /// State feedback from the DLQR (LQI) design, clamped at ±U_max.
    #[default]
    Lqr,
    /// Constrained model predictive control over the same model and weights (`[controller.mpc]`).
    Mpc,
}

/// The model predictive law (`controller.law = "mpc"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MpcConfig {
    /// Prediction horizon, in stages (`block_samples` samples each after the first
    /// `fine_stages`).
    pub horizon: usize,
    /// Samples per stage after the first `fine_stages`, the input held over each (move
    /// blocking: a longer look ahead for the same program size); 1 predicts every sample.
    pub block_samples: usize,
    /// Stages of one sample at the start of the horizon when `block_samples` > 1.
    pub fine_stages: usize,
    /// Keep the cart's servo in its linear range: the command within the velocity limit and
    /// the acceleration the command in flight asks for within the acceleration limit
    /// (`plant.cart`; the rotary plant's input is the voltage alone).
    pub servo_limits: bool,
    /// Pendulum angles, in degrees, about which the cart's model is linearised besides upright
    /// (gravity scaled by sin φ₀/φ₀, the cart's acceleration by cos φ₀); each cycle solves the
    /// program of the angle nearest the estimate's |φ|. Empty: upright alone.
    pub schedule_deg: Vec<f64>,
    /// Linearise the plant's nonlinear model (the one `controller.nonlinear_prediction`
    /// predicts with) along the trajectory the last solution predicts, every cycle, instead of
    /// about upright once (real-time iteration; not with `schedule_deg`).
    pub relinearise: bool,
    /// Solver iterations allowed per cycle (the compute budget); a solve that needs more falls
    /// back to the LQR command for that cycle.
    pub max_iterations: u32,
    /// Largest change of the command from one sample to the next, volt-equivalent per second
    /// (absent: no rate limit).
    pub rate_limit_per_s: Option<f64>,
    /// The predicted cart position (arm angle) is kept within ±this, in m (rad); absent: 90 % of
    /// `controller.soft_limit`, inside the supervisor's stop.
    pub position_limit: Option<f64>,
    /// Quadratic weight of the slack that keeps the position constraint soft.
    pub slack_weight: f64,
    /// Test hook: treat every k-th solve as failed (0: never), so the LQR fallback is exercised.
    pub fail_every: u32,
}

impl Default for MpcConfig {
    fn default() -> Self {
        MpcConfig {
            horizon: 30,
            block_samples: 1,
            fine_stages: 10,
            servo_limits: false,
            schedule_deg: Vec::new(),
            relinearise: false,
            max_iterations: 50,
            rate_limit_per_s: None,
            position_limit: None,
            slack_weight: 1e6,
            fail_every: 0,
        }
    }
}

impl MpcConfig {
    /// The position constraint for a supervisor stopping at ±`soft_limit`.
    pub fn position_limit_or(&self, soft_limit: f64) -> f64 {
        self.position_limit.unwrap_or(0.9 * soft_limit)
    }
}

/// Where the cart position comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum PositionSource {
    /// The separate linear (or arm) encoder node.
    #[default]
    Encoder,
    /// The drive's own position actual value (TPDO2).
    Drive,
}

/// The balancing controller.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerConfig {
    /// State weights (diagonal of Q); empty = the plant's document default.
    pub q: Vec<f64>,
    /// Input weight R.
    pub r: f64,
    /// Fixed gain instead of the designed one (e.g. document 001's K); empty = design it.
    pub gain: Vec<f64>,
    /// State estimator.
    pub estimator: Estimator,
    /// The Kalman filter's bias state on the pendulum encoder: standard deviation of its change
    /// per sample, in counts (0: no bias state; absent: the plant's default, none on the cart,
    /// 0.3 on the rotary plant).
    pub angle_bias_counts: Option<f64>,
    /// The Kalman filter predicts each sample with the plant's nonlinear model (integrated
    /// over the sample with the command that acted) instead of the linearised one; its gain
    /// stays the steady-state one. Far from upright the linear prediction is off: with it
    /// the cart is recovered from 31.6° (LQR) and 30.6° (MPC), with the nonlinear one from
    /// 36.2° and 38.4° (`controller study roa --u-max 10 --no-kicks`). Off by default.
    pub nonlinear_prediction: bool,
    /// Balancing law.
    pub law: Law,
    /// The model predictive law's horizon, budget and constraints.
    pub mpc: MpcConfig,
    /// Integral action on the cart position / arm angle.
    pub integral: bool,
    /// Weight of the position integral in the LQI design.
    pub integral_weight: f64,
    /// Command saturation ±U_max (volt-equivalent; volts for the rotary plant).
    pub u_max: f64,
    /// Pendulum angle beyond which the supervisor stops, in degrees.
    pub angle_limit_deg: f64,
    /// Soft rail limit of the cart, in m (arm limit in rad for the rotary plant).
    pub soft_limit: f64,
    /// Encoder data older than this many cycles stops the loop.
    pub stale_cycles: u32,
    /// Configure and enable again a drive that rebooted (its boot-up seen while the loop runs):
    /// SDO configuration, NMT start, the CiA 402 enable sequence, estimator and law reset.
    /// Otherwise the reboot is a fault stop. Encoders that reboot always stop the loop.
    pub re_enable: bool,
    /// Where the cart position comes from.
    pub position_source: PositionSource,
    /// Sign and scale per measured signal and for the command (wiring differs per rig).
    pub position_sign: f64,
    pub angle_sign: f64,
    pub command_sign: f64,
    /// Swing up from hanging down before balancing.
    pub swing_up: bool,
    /// Constant offset the drive adds to its velocity demand, in m/s (what `controller
    /// identify` measures as the servo's bias): the command gets −b/K, K = the model's
    /// `plant.cart.servo_gain`, so that the demand sent cancels it. Cart only.
    pub velocity_bias_m_s: f64,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        ControllerConfig {
            q: Vec::new(),
            r: 1.0,
            gain: Vec::new(),
            estimator: Estimator::Kalman,
            angle_bias_counts: None,
            nonlinear_prediction: false,
            law: Law::Lqr,
            mpc: MpcConfig::default(),
            integral: false,
            integral_weight: 1.0,
            u_max: 10.0,
            angle_limit_deg: 30.0,
            soft_limit: 0.45,
            stale_cycles: 2,
            re_enable: false,
            position_source: PositionSource::Encoder,
            position_sign: 1.0,
            angle_sign: 1.0,
            command_sign: 1.0,
            swing_up: false,
            velocity_bias_m_s: 0.0,
        }
    }
}

/// A reference step: `value` added at `at_s`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Step {
    pub value: f64,
    pub at_s: f64,
}

/// An impulsive disturbance: the pendulum's angular velocity jumps by `delta_rad_s` at `at_s`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Kick {
    pub at_s: f64,
    pub delta_rad_s: f64,
}

/// Simulated-bus faults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct BusFaults {
    /// Probability that a frame is lost.
    pub drop_probability: f64,
    /// Probability that a frame is corrupted (receivers drop it on CRC).
    pub corrupt_probability: f64,
    /// Bus-off from `at_s` for `duration_s`.
    pub bus_off: Option<BusOff>,
}

/// A bus-off period.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BusOff {
    pub at_s: f64,
    pub duration_s: f64,
}

/// What the master expects of each node before it configures it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct DevicesConfig {
    pub drive: DeviceConfig,
    pub cart_encoder: DeviceConfig,
    pub pendulum_encoder: DeviceConfig,
}

/// One node: its device description and the identity it must report (each optional).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct DeviceConfig {
    /// The node's device description (CiA 306 EDS or DCF); a relative path is taken from the
    /// configuration file's directory. Checked against the catalogue before the bus is
    /// touched; it also tells how many PDOs the node has.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub eds: Option<std::path::PathBuf>,
    /// Device type (0x1000), all 32 bits: checked at boot when set.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub device_type: Option<u32>,
    /// Vendor id (0x1018:01): checked at boot when set.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub vendor_id: Option<u32>,
    /// Product code (0x1018:02): checked at boot when set.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub product_code: Option<u32>,
}

impl DevicesConfig {
    /// The three nodes with their names in the configuration.
    pub fn all(&self) -> [(&'static str, &DeviceConfig); 3] {
        [
            ("drive", &self.drive),
            ("cart_encoder", &self.cart_encoder),
            ("pendulum_encoder", &self.pendulum_encoder),
        ]
    }

    fn resolve_relative_to(&mut self, dir: &std::path::Path) {
        for device in [
            &mut self.drive,
            &mut self.cart_encoder,
            &mut self.pendulum_encoder,
        ] {
            if let Some(path) = device.eds.as_mut() {
                if path.is_relative() {
                    *path = dir.join(&*path);
                }
            }
        }
    }
}

/// The simulated scenario (initial state, references, disturbances).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ScenarioConfig {
    /// Simulated duration, in s.
    pub duration_s: f64,
    /// Initial pendulum angle from upright, in degrees (180 = hanging down).
    pub initial_angle_deg: f64,
    /// Initial cart position (arm angle for rotary), in m (rad).
    pub initial_position: f64,
    /// Reference steps of the cart position (arm angle for rotary).
    pub steps: Vec<Step>,
    /// Square-wave reference: amplitude and period (0 = off).
    pub square_amplitude: f64,
    pub square_period_s: f64,
    /// Impulsive disturbances.
    pub kicks: Vec<Kick>,
    /// Faults of the simulated control bus.
    pub bus_faults: BusFaults,
    /// Seed of the simulated bus.
    pub seed: u64,
}

impl Default for ScenarioConfig {
    fn default() -> Self {
        ScenarioConfig {
            duration_s: 10.0,
            initial_angle_deg: 0.0,
            initial_position: 0.0,
            steps: vec![Step {
                value: 0.1,
                at_s: 3.0,
            }],
            square_amplitude: 0.0,
            square_period_s: 0.0,
            kicks: Vec::new(),
            bus_faults: BusFaults::default(),
            seed: 1,
        }
    }
}

/// The experiment of `controller identify` (`[identify]`): how far and how hard it may move
/// the rig. Every key is optional; an absent one takes the plant's default (the cart's: ±5 cm
/// travel, ±0.08 pulses of 0.3 s; the rotary arm's: ±0.5 rad, ±0.05 V pulses of 3 s on a
/// hold with a velocity term).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct IdentifyConfig {
    /// Largest distance from the start the cart (m) or arm (rad) may reach.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub travel: Option<f64>,
    /// Amplitude of the servo pulses (volt-equivalent, or V).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pulse: Option<f64>,
    /// Length of each servo pulse and of each pause between them, in s.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pulse_s: Option<f64>,
    /// Amplitude of the open-loop probe pulse (volt-equivalent, or V).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub probe_pulse: Option<f64>,
    /// Length of the probe pulse, in s (it then rests as long).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub probe_s: Option<f64>,
    /// Position gain of the weak hold between pulses, in 1/s.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hold_per_s: Option<f64>,
    /// Velocity gain of the weak hold: command per velocity, in units of the nominal gain.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hold_velocity: Option<f64>,
    /// How long the hold alone runs between the excitation and the free swing, in s.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rest_s: Option<f64>,
    /// Amplitude of the resonant excitation of the pendulum (m or rad).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub excitation: Option<f64>,
    /// How long the free swing is recorded, in s.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub swing_s: Option<f64>,
    /// Largest command of the experiment (volt-equivalent, or V).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub command_limit: Option<f64>,
}

/// A configuration error: names the offending value and what was expected.
#[derive(Debug, Clone, PartialEq)]
pub struct ConfigError(pub String);

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for ConfigError {}

macro_rules! ensure {
    ($cond:expr, $($arg:tt)*) => {
        #[allow(clippy::neg_cmp_op_on_partial_ord)]
        if !$cond {
            return Err(ConfigError(format!($($arg)*)));
        }
    };
}

impl Config {
    /// Parse and validate a TOML document; fields not given keep their defaults.
    ///
    /// # Errors
    /// A TOML syntax error, an unknown key, a wrong type or an out-of-range value.
    pub fn from_toml_str(text: &str) -> Result<Self, ConfigError> {
        let mut config: Config =
            toml::from_str(text).map_err(|e| ConfigError(one_line(&e.to_string())))?;
        config.apply_plant_defaults();
        config.sync_catalogue_timing()?;
        config.validate()?;
        Ok(config)
    }

    /// The configuration a program was started with: the file given with `--config`, or the
    /// embedded default. Every program of the rig loads it this way.
    ///
    /// # Errors
    /// An unreadable file or an invalid configuration, the message naming `--config FILE` and
    /// the bad value.
    pub fn load(path: Option<&std::path::Path>) -> Result<Self, ConfigError> {
        match path {
            None => Config::from_toml_str(DEFAULT_TOML)
                .map_err(|e| ConfigError(format!("built-in configuration: {e}"))),
            Some(p) => {
                let text = std::fs::read_to_string(p).map_err(|e| {
                    ConfigError(format!("--config {}: cannot read: {e}", p.display()))
                })?;
                let mut config = Config::from_toml_str(&text)
                    .map_err(|e| ConfigError(format!("--config {}: {e}", p.display())))?;
                if let Some(dir) = p.parent() {
                    config.devices.resolve_relative_to(dir);
                }
                Ok(config)
            }
        }
    }

    /// The configuration as TOML (what `print-config` shows).
    pub fn to_toml_string(&self) -> String {
        toml::to_string_pretty(self).unwrap_or_else(|e| format!("# cannot print: {e}\n"))
    }

    /// The plant the emulators run, at the scenario's initial state: the `[plant]` model with
    /// `[truth]` applied.
    pub fn true_plant(&self) -> plant::Plant {
        let scenario = &self.scenario;
        let angle = scenario.initial_angle_deg.to_radians();
        match self.plant.kind {
            PlantKind::Cart => {
                let model = &self.plant.cart;
                let cart = plant::CartPlant::new(
                    self.truth.cart.apply(model),
                    [scenario.initial_position, 0.0, angle, 0.0],
                );
                plant::Plant::Cart(cart.with_command_bias(self.truth.cart.command_bias(model)))
            }
            PlantKind::Rotary => plant::Plant::Rotary(plant::RotaryPlant::new(
                self.truth.rotary.apply(&self.plant.rotary),
                [scenario.initial_position, angle, 0.0, 0.0],
            )),
        }
    }

    /// The emulated physics: the true plant stepped at `drive.physics_rate_hz`, with the
    /// scenario's kicks.
    pub fn simulator(&self) -> plant::Simulator {
        let kicks = self
            .scenario
            .kicks
            .iter()
            .map(|k| plant::ScheduledKick {
                at_s: k.at_s,
                delta_rad_s: k.delta_rad_s,
            })
            .collect();
        plant::Simulator::new(self.true_plant(), 1.0 / self.drive.physics_rate_hz, kicks)
    }

    /// Give a rotary plant what it needs where the file kept the cart's defaults: the vendor
    /// voltage mode, the voltage RPDO and rotary arm encoder of `Catalogue::rotary()`, an arm
    /// reference instead of the cart's 0.1 m step.
    pub fn apply_plant_defaults(&mut self) {
        if self.plant.kind != PlantKind::Rotary {
            return;
        }
        let cart = protocol::catalogue::Catalogue::cart();
        let rotary = protocol::catalogue::Catalogue::rotary();
        if self.drive.mode == DriveMode::CyclicSynchronousVelocity {
            self.drive.mode = DriveMode::Voltage;
        }
        if self.controller.soft_limit == ControllerConfig::default().soft_limit {
            // The cart's 0.45 m means nothing to the arm: stop 0.5 rad inside its hard limit.
            self.controller.soft_limit = (self.plant.rotary.arm_limit_rad - 0.5).max(0.1);
        }
        if self.catalogue.drive_rpdo1.mapping == cart.drive_rpdo1.mapping {
            self.catalogue.drive_rpdo1.mapping = rotary.drive_rpdo1.mapping;
        }
        if self.catalogue.scaling == cart.scaling {
            self.catalogue.scaling = rotary.scaling;
        }
    }

    /// Make the catalogue's SYNC period and heartbeat times those of `[timing]`.
    ///
    /// # Errors
    /// A catalogue value set to something else than its default and than `[timing]` says.
    pub fn sync_catalogue_timing(&mut self) -> Result<(), ConfigError> {
        // Untouched by the file: the catalogue's own default, or as `Config::default()` synced it.
        let defaults = protocol::catalogue::Catalogue::default();
        let timing_defaults = TimingConfig::default();
        let synced = [
            (timing_defaults.sample_period_s * 1e6).round() as u32,
            timing_defaults.heartbeat_period_ms.into(),
            timing_defaults.heartbeat_timeout_ms.into(),
        ];
        let period_us = (self.timing.sample_period_s * 1e6).round() as u32;
        let cat = &mut self.catalogue;
        for (i, (name, have, default, want)) in [
            (
                "catalogue.sync.period_us",
                cat.sync.period_us,
                defaults.sync.period_us,
                period_us,
            ),
            (
                "catalogue.heartbeat.period_ms",
                cat.heartbeat.period_ms.into(),
                defaults.heartbeat.period_ms.into(),
                self.timing.heartbeat_period_ms.into(),
            ),
            (
                "catalogue.heartbeat.timeout_ms",
                cat.heartbeat.timeout_ms.into(),
                defaults.heartbeat.timeout_ms.into(),
                self.timing.heartbeat_timeout_ms.into(),
            ),
        ]
        .into_iter()
        .enumerate()
        {
            ensure!(
                have == default || have == synced[i] || have == want,
                "{name} = {have}: disagrees with [timing] ({want}); set the [timing] value instead"
            );
        }
        let rpdo_ms = self.timing.rpdo_timeout_ms().min(u32::from(u16::MAX)) as u16;
        ensure!(
            cat.drive_rpdo1.event_timer_ms == defaults.drive_rpdo1.event_timer_ms
                || u32::from(cat.drive_rpdo1.event_timer_ms) == timing_defaults.rpdo_timeout_ms()
                || cat.drive_rpdo1.event_timer_ms == rpdo_ms,
            "catalogue.drive_rpdo1.event_timer_ms = {}: disagrees with [timing] ({rpdo_ms}); set timing.rpdo_timeout_periods instead",
            cat.drive_rpdo1.event_timer_ms
        );
        cat.drive_rpdo1.event_timer_ms = rpdo_ms;
        cat.sync.period_us = period_us;
        cat.heartbeat.period_ms = self.timing.heartbeat_period_ms;
        cat.heartbeat.timeout_ms = self.timing.heartbeat_timeout_ms;
        Ok(())
    }

    /// Check every value that has a range.
    ///
    /// # Errors
    /// The first out-of-range value, named by its TOML key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let t = &self.timing;
        ensure!(
            t.sample_period_s.is_finite() && t.sample_period_s > 0.0 && t.sample_period_s <= 1.0,
            "timing.sample_period_s = {}: sample time must be in (0, 1] s",
            t.sample_period_s
        );
        ensure!(
            t.heartbeat_period_ms > 0,
            "timing.heartbeat_period_ms = 0: must be > 0"
        );
        ensure!(
            t.heartbeat_timeout_ms > t.heartbeat_period_ms,
            "timing.heartbeat_timeout_ms = {}: must exceed timing.heartbeat_period_ms = {}",
            t.heartbeat_timeout_ms,
            t.heartbeat_period_ms
        );
        ensure!(
            t.enable_timeout_ms > 0,
            "timing.enable_timeout_ms = 0: must be > 0"
        );
        ensure!(
            t.rpdo_timeout_periods >= 1,
            "timing.rpdo_timeout_periods = 0: must be >= 1"
        );
        ensure!(
            self.bus.bitrate >= 10_000 && self.bus.bitrate <= 1_000_000,
            "bus.bitrate = {}: classic CAN bit rate must be in 10000..=1000000 bit/s",
            self.bus.bitrate
        );
        let c = &self.plant.cart;
        for (name, v) in [
            ("plant.cart.length_m", c.length_m),
            ("plant.cart.servo_time_constant_s", c.servo_time_constant_s),
            ("plant.cart.servo_gain", c.servo_gain),
            ("plant.cart.gravity_m_s2", c.gravity_m_s2),
            ("plant.cart.rail_limit_m", c.rail_limit_m),
            ("plant.cart.command_limit", c.command_limit),
            ("plant.cart.velocity_limit_m_s", c.velocity_limit_m_s),
            (
                "plant.cart.acceleration_limit_m_s2",
                c.acceleration_limit_m_s2,
            ),
            (
                "plant.rotary.voltage_limit_v",
                self.plant.rotary.voltage_limit_v,
            ),
            (
                "plant.rotary.arm_limit_rad",
                self.plant.rotary.arm_limit_rad,
            ),
            ("drive.physics_rate_hz", self.drive.physics_rate_hz),
            (
                "drive.quick_stop_decel_m_s2",
                self.drive.quick_stop_decel_m_s2,
            ),
            ("drive.profile_accel_m_s2", self.drive.profile_accel_m_s2),
            ("controller.r", self.controller.r),
            ("controller.u_max", self.controller.u_max),
            (
                "controller.angle_limit_deg",
                self.controller.angle_limit_deg,
            ),
            ("controller.soft_limit", self.controller.soft_limit),
            ("scenario.duration_s", self.scenario.duration_s),
        ] {
            ensure!(
                v.is_finite() && v > 0.0,
                "{name} = {v}: must be a finite number > 0"
            );
        }
        ensure!(
            c.pivot_friction_per_s >= 0.0,
            "plant.cart.pivot_friction_per_s = {}: must be >= 0",
            c.pivot_friction_per_s
        );
        ensure!(
            self.plant.rotary.breakaway_voltage_v >= 0.0,
            "plant.rotary.breakaway_voltage_v = {}: must be >= 0",
            self.plant.rotary.breakaway_voltage_v
        );
        self.validate_truth()?;
        ensure!(
            self.drive.physics_rate_hz * t.sample_period_s >= 1.0,
            "drive.physics_rate_hz = {}: must be at least one step per sample period ({} s)",
            self.drive.physics_rate_hz,
            t.sample_period_s
        );
        let every = f64::from(self.drive.plant_state_every);
        ensure!(
            self.drive.plant_state_every >= 1
                && every <= self.drive.physics_rate_hz * t.sample_period_s,
            "drive.plant_state_every = {}: must be from 1 to the physics steps in a sample period ({})",
            self.drive.plant_state_every,
            (self.drive.physics_rate_hz * t.sample_period_s).floor()
        );
        for (name, v) in [
            (
                "encoders.cart_noise_counts",
                self.encoders.cart_noise_counts,
            ),
            (
                "encoders.pendulum_noise_counts",
                self.encoders.pendulum_noise_counts,
            ),
            (
                "controller.integral_weight",
                self.controller.integral_weight,
            ),
        ] {
            ensure!(
                v.is_finite() && v >= 0.0,
                "{name} = {v}: must be a finite number >= 0"
            );
        }
        for (i, q) in self.controller.q.iter().enumerate() {
            ensure!(
                q.is_finite() && *q >= 0.0,
                "controller.q[{i}] = {q}: weights must be >= 0"
            );
        }
        ensure!(
            self.controller.velocity_bias_m_s.is_finite()
                && (self.controller.velocity_bias_m_s == 0.0 || self.plant.kind == PlantKind::Cart),
            "controller.velocity_bias_m_s = {}: must be finite, and 0 unless plant.kind = \"cart\"",
            self.controller.velocity_bias_m_s
        );
        if let Some(v) = self.controller.angle_bias_counts {
            ensure!(
                v.is_finite() && v >= 0.0,
                "controller.angle_bias_counts = {v}: must be a finite number >= 0 counts"
            );
        }
        self.validate_mpc()?;
        let i = &self.identify;
        for (name, v) in [
            ("identify.travel", i.travel),
            ("identify.pulse", i.pulse),
            ("identify.pulse_s", i.pulse_s),
            ("identify.probe_pulse", i.probe_pulse),
            ("identify.probe_s", i.probe_s),
            ("identify.hold_per_s", i.hold_per_s),
            ("identify.excitation", i.excitation),
            ("identify.swing_s", i.swing_s),
            ("identify.command_limit", i.command_limit),
        ] {
            if let Some(v) = v {
                ensure!(
                    v.is_finite() && v > 0.0,
                    "{name} = {v}: must be a finite number > 0"
                );
            }
        }
        for (name, v) in [
            ("identify.hold_velocity", i.hold_velocity),
            ("identify.rest_s", i.rest_s),
        ] {
            if let Some(v) = v {
                ensure!(
                    v.is_finite() && v >= 0.0,
                    "{name} = {v}: must be a finite number >= 0"
                );
            }
        }
        for (name, v) in [
            ("controller.position_sign", self.controller.position_sign),
            ("controller.angle_sign", self.controller.angle_sign),
            ("controller.command_sign", self.controller.command_sign),
        ] {
            ensure!(
                v.is_finite() && v != 0.0,
                "{name} = {v}: must be a finite, non-zero scale"
            );
        }
        let f = &self.scenario.bus_faults;
        for (name, p) in [
            ("scenario.bus_faults.drop_probability", f.drop_probability),
            (
                "scenario.bus_faults.corrupt_probability",
                f.corrupt_probability,
            ),
        ] {
            ensure!(
                (0.0..=1.0).contains(&p),
                "{name} = {p}: probability must be in [0, 1]"
            );
        }
        ensure!(
            self.scenario.initial_angle_deg.is_finite(),
            "scenario.initial_angle_deg = {}: must be finite",
            self.scenario.initial_angle_deg
        );
        self.catalogue
            .validate()
            .map_err(|e| ConfigError(format!("catalogue: {e}")))?;
        if self.plant.kind == PlantKind::Rotary && self.drive.mode != DriveMode::Voltage {
            // The rotary plant is driven by motor voltage; a velocity mode makes no sense there.
            return Err(ConfigError(format!(
                "drive.mode = {:?}: the rotary plant needs drive.mode = \"voltage\"",
                self.drive.mode
            )));
        }
        Ok(())
    }
}

impl Config {
    /// Check `[controller.mpc]`.
    fn validate_mpc(&self) -> Result<(), ConfigError> {
        let m = &self.controller.mpc;
        ensure!(
            (1..=500).contains(&m.horizon),
            "controller.mpc.horizon = {}: must be from 1 to 500 stages",
            m.horizon
        );
        ensure!(
            (1..=100).contains(&m.block_samples),
            "controller.mpc.block_samples = {}: must be from 1 to 100 samples",
            m.block_samples
        );
        ensure!(
            m.max_iterations >= 1,
            "controller.mpc.max_iterations = 0: must be >= 1"
        );
        for &d in &m.schedule_deg {
            ensure!(
                d.is_finite() && d > 0.0 && d < 80.0,
                "controller.mpc.schedule_deg: {d}: every angle must be above 0° and below 80°"
            );
        }
        ensure!(
            !m.relinearise || m.schedule_deg.is_empty(),
            "controller.mpc.relinearise and controller.mpc.schedule_deg: choose one (a model \
             along the trajectory, or models about fixed angles)"
        );
        for (name, v) in [
            ("controller.mpc.rate_limit_per_s", m.rate_limit_per_s),
            ("controller.mpc.position_limit", m.position_limit),
            ("controller.mpc.slack_weight", Some(m.slack_weight)),
        ] {
            if let Some(v) = v {
                ensure!(
                    v.is_finite() && v > 0.0,
                    "{name} = {v}: must be a finite number > 0"
                );
            }
        }
        Ok(())
    }

    /// Check `[truth]` as the model's values are checked.
    fn validate_truth(&self) -> Result<(), ConfigError> {
        let truth = &self.truth;
        for (name, v) in [
            ("truth.cart_encoder_direction", truth.cart_encoder_direction),
            (
                "truth.pendulum_encoder_direction",
                truth.pendulum_encoder_direction,
            ),
            ("truth.drive_direction", truth.drive_direction),
        ] {
            ensure!(v == 1 || v == -1, "{name} = {v}: must be 1 or -1");
        }
        let (c, r) = (&truth.cart, &truth.rotary);
        let positive = [
            ("truth.cart.servo_time_constant_s", c.servo_time_constant_s),
            ("truth.cart.servo_gain", c.servo_gain),
            ("truth.cart.length_m", c.length_m),
            (
                "truth.rotary.torque_constant_n_m_a",
                r.torque_constant_n_m_a,
            ),
            ("truth.rotary.arm_inertia_kg_m2", r.arm_inertia_kg_m2),
            (
                "truth.rotary.pendulum_inertia_kg_m2",
                r.pendulum_inertia_kg_m2,
            ),
            ("truth.rotary.pendulum_com_m", r.pendulum_com_m),
        ];
        for (name, v) in positive {
            if let Some(v) = v {
                ensure!(
                    v.is_finite() && v > 0.0,
                    "{name} = {v}: must be a finite number > 0"
                );
            }
        }
        let non_negative = [
            ("truth.cart.pivot_friction_per_s", c.pivot_friction_per_s),
            ("truth.rotary.back_emf_v_s_rad", r.back_emf_v_s_rad),
            (
                "truth.rotary.arm_damping_n_m_s_rad",
                r.arm_damping_n_m_s_rad,
            ),
            (
                "truth.rotary.pendulum_damping_n_m_s_rad",
                r.pendulum_damping_n_m_s_rad,
            ),
            ("truth.rotary.breakaway_voltage_v", r.breakaway_voltage_v),
        ];
        for (name, v) in non_negative {
            if let Some(v) = v {
                ensure!(
                    v.is_finite() && v >= 0.0,
                    "{name} = {v}: must be a finite number >= 0"
                );
            }
        }
        if let Some(v) = c.velocity_bias_m_s {
            ensure!(
                v.is_finite(),
                "truth.cart.velocity_bias_m_s = {v}: must be finite"
            );
        }
        // The printed model moved by the table's changes must still be a mechanism: a
        // positive-definite mass matrix.
        let p = r.apply(&self.plant.rotary);
        let det = p.arm_inertia_kg_m2 * p.pendulum_inertia_kg_m2 - p.coupling_kg_m2.powi(2);
        ensure!(
            p.arm_inertia_kg_m2 > 0.0 && det.is_finite() && det > 0.0,
            "truth.rotary: a = {}, b = {}, c = {} kg·m²: the true inertias must give a·c > b² (a positive-definite mass matrix)",
            p.arm_inertia_kg_m2,
            p.coupling_kg_m2,
            p.pendulum_inertia_kg_m2
        );
        Ok(())
    }
}

fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

#[cfg(test)]
mod test {
    use super::*;

    #[test]
    fn shipped_default_file_is_the_default() {
        let parsed = Config::from_toml_str(DEFAULT_TOML).unwrap();
        assert_eq!(parsed, Config::default());
    }

    #[test]
    fn plant_state_every_is_between_one_and_a_sample_period_of_steps() {
        let with =
            |every: u32| Config::from_toml_str(&format!("[drive]\nplant_state_every = {every}\n"));
        assert_eq!(with(10).unwrap().drive.plant_state_every, 10);
        for bad in [0, 11] {
            let err = with(bad).unwrap_err();
            assert!(
                err.0.contains(&format!("drive.plant_state_every = {bad}")),
                "{err}"
            );
        }
    }

    #[test]
    fn identify_and_velocity_bias_are_checked_by_key() {
        let c = Config::from_toml_str(
            "[identify]\ntravel = 0.03\n[controller]\nvelocity_bias_m_s = 0.02\n",
        )
        .unwrap();
        assert_eq!(c.identify.travel, Some(0.03));
        assert_eq!(c.identify.pulse, None);
        assert_eq!(c.controller.velocity_bias_m_s, 0.02);
        let err = Config::from_toml_str("[identify]\nswing_s = -1.0\n").unwrap_err();
        assert_eq!(err.0, "identify.swing_s = -1: must be a finite number > 0");
        let err = Config::from_toml_str("[identify]\nhold_velocity = -1.0\n").unwrap_err();
        assert_eq!(
            err.0,
            "identify.hold_velocity = -1: must be a finite number >= 0"
        );
        let err = Config::from_toml_str("[identify]\npulse_s = 0.0\n").unwrap_err();
        assert_eq!(err.0, "identify.pulse_s = 0: must be a finite number > 0");
        let err = Config::from_toml_str(
            "[plant]\nkind = \"rotary\"\n[drive]\nmode = \"voltage\"\n[controller]\nvelocity_bias_m_s = 0.1\n",
        )
        .unwrap_err();
        assert!(
            err.0.starts_with("controller.velocity_bias_m_s = 0.1:"),
            "{err}"
        );
    }

    #[test]
    fn printed_config_parses_back() {
        let config = Config::default();
        let text = config.to_toml_string();
        assert_eq!(Config::from_toml_str(&text).unwrap(), config);
    }

    #[test]
    fn rotary_gets_the_voltage_mode_and_catalogue() {
        let c = Config::from_toml_str("[plant]\nkind = \"rotary\"\n").unwrap();
        assert_eq!(c.drive.mode, DriveMode::Voltage);
        assert_eq!(
            c.catalogue.drive_rpdo1.mapping,
            protocol::catalogue::Catalogue::rotary().drive_rpdo1.mapping
        );
        assert_eq!(c.catalogue.sync.period_us, 10_000);
    }

    #[test]
    fn timing_drives_the_catalogue() {
        let c = Config::from_toml_str(
            "[timing]\nsample_period_s = 0.005\nheartbeat_timeout_ms = 400\n",
        )
        .unwrap();
        assert_eq!(c.catalogue.sync.period_us, 5000);
        assert_eq!(c.catalogue.heartbeat.timeout_ms, 400);
        assert_eq!(c.catalogue.drive_rpdo1.event_timer_ms, 15);
    }

    #[test]
    fn load_reads_the_file_or_the_default_and_names_the_file() {
        assert_eq!(Config::load(None).unwrap(), Config::default());
        let missing = std::path::Path::new("no/such/rig.toml");
        let err = Config::load(Some(missing)).unwrap_err();
        assert!(
            err.0.starts_with("--config no/such/rig.toml: cannot read"),
            "{err}"
        );
        let bad = std::env::temp_dir().join(format!("rig-load-{}.toml", std::process::id()));
        std::fs::write(&bad, "[drive]\nphysics_rate_hz = 0\n").unwrap();
        let err = Config::load(Some(&bad)).unwrap_err();
        std::fs::remove_file(&bad).unwrap();
        assert!(err.0.contains("drive.physics_rate_hz = 0"), "{err}");
        assert!(
            err.0.starts_with(&format!("--config {}", bad.display())),
            "{err}"
        );
    }

    #[test]
    fn enable_timeout_defaults_to_the_boot_timeout_and_must_be_positive() {
        assert_eq!(Config::default().timing.enable_timeout_ms, 5000);
        let c = Config::from_toml_str("[timing]\nenable_timeout_ms = 750\n").unwrap();
        assert_eq!(c.timing.enable_timeout_ms, 750);
        let err = Config::from_toml_str("[timing]\nenable_timeout_ms = 0\n").unwrap_err();
        assert!(err.0.contains("timing.enable_timeout_ms = 0"), "{err}");
    }

    #[test]
    fn errors_name_the_value() {
        let err = Config::from_toml_str("[timing]\nsample_period_s = 0\n").unwrap_err();
        assert!(err.0.contains("timing.sample_period_s = 0"), "{err}");
        let err = Config::from_toml_str(
            "[plant]\nkind = \"rotary\"\n[drive]\nmode = \"profile-velocity\"\n",
        )
        .unwrap_err();
        assert!(err.0.contains("drive.mode"), "{err}");
        let err = Config::from_toml_str("[catalogue.sync]\nperiod_us = 5000\n").unwrap_err();
        assert!(err.0.contains("catalogue.sync.period_us = 5000"), "{err}");
        let err = Config::from_toml_str("[timing]\nsample_periods = 0.01\n").unwrap_err();
        assert!(err.0.contains("sample_periods"), "{err}");
        let err =
            Config::from_toml_str("[scenario.bus_faults]\ndrop_probability = 1.5\n").unwrap_err();
        assert!(err.0.contains("drop_probability = 1.5"), "{err}");
    }

    #[test]
    fn the_mpc_table_is_checked_by_key() {
        let c = Config::from_toml_str("[controller]\nlaw = \"mpc\"\n").unwrap();
        assert_eq!(c.controller.law, Law::Mpc);
        assert_eq!(c.controller.mpc, MpcConfig::default());
        assert_eq!(c.controller.mpc.position_limit_or(0.45), 0.9 * 0.45);
        for (toml, named) in [
            ("horizon = 0", "controller.mpc.horizon = 0"),
            ("max_iterations = 0", "controller.mpc.max_iterations = 0"),
            (
                "rate_limit_per_s = -1.0",
                "controller.mpc.rate_limit_per_s = -1",
            ),
            ("position_limit = 0.0", "controller.mpc.position_limit = 0"),
            (
                "relinearise = true\nschedule_deg = [20.0]",
                "controller.mpc.relinearise and controller.mpc.schedule_deg",
            ),
        ] {
            let err = Config::from_toml_str(&format!("[controller.mpc]\n{toml}\n")).unwrap_err();
            assert!(err.0.contains(named), "{toml}: {err}");
        }
    }
}

#[cfg(test)]
mod truth {
    use super::*;

    fn cart_params(config: &Config) -> (plant::CartParams, f64) {
        match config.true_plant() {
            plant::Plant::Cart(c) => (*c.params(), c.command_bias()),
            plant::Plant::Rotary(_) => panic!("the cart was configured"),
        }
    }

    #[test]
    fn absent_truth_is_the_model() {
        let config = Config::default();
        assert_eq!(cart_params(&config), (config.plant.cart, 0.0));
        // A changed model changes the truth with it.
        let config =
            Config::from_toml_str("[plant.cart]\nservo_gain = 2.0\nlength_m = 0.3\n").unwrap();
        let (truth, _) = cart_params(&config);
        assert_eq!((truth.servo_gain, truth.length_m), (2.0, 0.3));
        let rotary = Config::from_toml_str("[plant]\nkind = \"rotary\"\n").unwrap();
        let plant::Plant::Rotary(r) = rotary.true_plant() else {
            panic!("rotary configured")
        };
        assert_eq!(*r.params(), rotary.plant.rotary.params());
    }

    #[test]
    fn cart_truth_reaches_the_emulated_plant_and_not_the_model() {
        let config = Config::from_toml_str(
            "[truth.cart]\nservo_time_constant_s = 0.025\nservo_gain = 0.8\nvelocity_bias_m_s = 0.03\n\
             length_m = 0.3\npivot_friction_per_s = 0.1\n",
        )
        .unwrap();
        assert_eq!(config.plant.cart, plant::CartParams::document_000());
        let (truth, bias) = cart_params(&config);
        assert_eq!(
            truth,
            plant::CartParams {
                servo_time_constant_s: 0.025,
                servo_gain: 0.8,
                length_m: 0.3,
                pivot_friction_per_s: 0.1,
                ..plant::CartParams::document_000()
            }
        );
        // The bias is a velocity demand offset, converted with the model's gain.
        assert_eq!(bias, 0.03);
        let config = Config::from_toml_str(
            "[plant.cart]\nservo_gain = 2.0\n[truth.cart]\nvelocity_bias_m_s = 0.03\n",
        )
        .unwrap();
        assert_eq!(cart_params(&config).1, 0.015);
        assert_eq!(config.simulator().step_s(), 1e-3);
    }

    #[test]
    fn rotary_truth_moves_the_lumped_model() {
        let config = Config::from_toml_str(
            "[plant]\nkind = \"rotary\"\n[truth.rotary]\nback_emf_v_s_rad = 0.04\n\
             breakaway_voltage_v = 1.83\n",
        )
        .unwrap();
        let plant::Plant::Rotary(r) = config.true_plant() else {
            panic!("rotary configured")
        };
        let model = config.plant.rotary.params();
        let p = r.params();
        assert_eq!(p.breakaway_voltage_v, 1.83);
        assert_eq!(model.breakaway_voltage_v, 0.0);
        let want = model.back_emf_damping + model.torque_per_volt * (0.04 - 0.03334);
        assert!((p.back_emf_damping - want).abs() < 1e-15, "{p:?}");
        assert_eq!(p.arm_inertia_kg_m2, model.arm_inertia_kg_m2);
    }

    #[test]
    fn truth_values_are_checked_and_named() {
        for (text, message) in [
            (
                "[truth.cart]\nservo_gain = -1\n",
                "truth.cart.servo_gain = -1: must be a finite number > 0",
            ),
            (
                "[truth.cart]\nservo_time_constant_s = 0\n",
                "truth.cart.servo_time_constant_s = 0: must be a finite number > 0",
            ),
            (
                "[truth.cart]\nlength_m = nan\n",
                "truth.cart.length_m = NaN: must be a finite number > 0",
            ),
            (
                "[truth.cart]\npivot_friction_per_s = -0.1\n",
                "truth.cart.pivot_friction_per_s = -0.1: must be a finite number >= 0",
            ),
            (
                "[truth.cart]\nvelocity_bias_m_s = inf\n",
                "truth.cart.velocity_bias_m_s = inf: must be finite",
            ),
            (
                "[truth]\ncart_encoder_direction = 0\n",
                "truth.cart_encoder_direction = 0: must be 1 or -1",
            ),
            (
                "[truth]\npendulum_encoder_direction = 2\n",
                "truth.pendulum_encoder_direction = 2: must be 1 or -1",
            ),
            (
                "[truth]\ndrive_direction = -2\n",
                "truth.drive_direction = -2: must be 1 or -1",
            ),
            (
                "[truth.rotary]\ntorque_constant_n_m_a = 0\n",
                "truth.rotary.torque_constant_n_m_a = 0: must be a finite number > 0",
            ),
            (
                "[truth.rotary]\npendulum_damping_n_m_s_rad = -1\n",
                "truth.rotary.pendulum_damping_n_m_s_rad = -1: must be a finite number >= 0",
            ),
            (
                "[truth.rotary]\npendulum_com_m = 1e-6\npendulum_inertia_kg_m2 = 1e-12\n",
                "the true inertias must give a·c > b²",
            ),
        ] {
            let err = Config::from_toml_str(text).unwrap_err();
            assert!(err.0.contains(message), "{text:?}: {err}");
        }
        let err = Config::from_toml_str("[truth.cart]\nservo_gain_factor = 1.3\n").unwrap_err();
        assert!(err.0.contains("servo_gain_factor"), "{err}");
        let ok = Config::from_toml_str(
            "[truth]\ncart_encoder_direction = -1\npendulum_encoder_direction = -1\n\
             drive_direction = -1\n",
        )
        .unwrap();
        assert_eq!(ok.truth.drive_direction, -1);
    }

    #[test]
    fn the_old_drive_deviation_keys_are_gone() {
        for key in ["velocity_bias_m_s", "servo_gain_factor"] {
            let err = Config::from_toml_str(&format!("[drive]\n{key} = 1.0\n")).unwrap_err();
            assert!(err.0.contains(key), "{err}");
        }
    }

    #[test]
    fn keys_are_set_one_by_one_as_written_in_the_file() {
        let mut truth = TruthConfig::default();
        truth.set("cart.servo_gain", "0.8").unwrap();
        truth.set("cart.servo_time_constant_s", "0.025").unwrap();
        truth.set("drive_direction", "-1").unwrap();
        truth.set("rotary.back_emf_v_s_rad", "0.04").unwrap();
        assert_eq!(truth.cart.servo_gain, Some(0.8));
        assert_eq!(truth.cart.servo_time_constant_s, Some(0.025));
        assert_eq!(truth.drive_direction, -1);
        assert_eq!(truth.rotary.back_emf_v_s_rad, Some(0.04));
        let err = truth.set("cart.servo_gain_factor", "1.3").unwrap_err();
        assert!(
            err.0.starts_with("truth.cart.servo_gain_factor = 1.3: ")
                && err.0.contains("unknown field"),
            "{err}"
        );
        let err = truth.set("cart.servo_gain", "fast").unwrap_err();
        assert!(err.0.starts_with("truth.cart.servo_gain = fast: "), "{err}");
        assert_eq!(
            truth.cart.servo_gain,
            Some(0.8),
            "a failed set changes nothing"
        );
    }

    #[test]
    fn printed_truth_parses_back() {
        let config = Config::from_toml_str(
            "[truth]\ndrive_direction = -1\n[truth.cart]\nservo_gain = 0.8\n",
        )
        .unwrap();
        let text = config.to_toml_string();
        assert!(text.contains("[truth.cart]\nservo_gain = 0.8\n"), "{text}");
        assert_eq!(Config::from_toml_str(&text).unwrap(), config);
    }
}

#[cfg(test)]
mod example_files {
    use super::*;

    #[test]
    fn the_can0_example_parses() {
        let text = include_str!("../../../config/cia402-can0.toml");
        let c = Config::from_toml_str(text).unwrap();
        assert_eq!(c.bus.control, "can0");
        assert_eq!(c.timing.boot_timeout_ms, 10_000);
        assert!(c.controller.integral);
    }

    #[test]
    fn device_descriptions_are_found_beside_the_configuration_file() {
        let dir = std::env::temp_dir().join(format!("rig-devices-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("rig.toml");
        std::fs::write(
            &path,
            "[devices.drive]\neds = \"drive.eds\"\nvendor_id = 0x29C\n\
             [devices.cart_encoder]\neds = \"/abs/enc.eds\"\n",
        )
        .unwrap();
        let c = Config::load(Some(&path)).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(c.devices.drive.eds, Some(dir.join("drive.eds")));
        assert_eq!(c.devices.drive.vendor_id, Some(0x29C));
        assert_eq!(c.devices.drive.device_type, None);
        assert_eq!(
            c.devices.cart_encoder.eds,
            Some(std::path::PathBuf::from("/abs/enc.eds"))
        );
        assert_eq!(c.devices.pendulum_encoder, DeviceConfig::default());
        let bad = Config::from_toml_str("[devices.drive]\nvendor = 1\n").unwrap_err();
        assert!(bad.to_string().contains("vendor"), "{bad}");
    }
}
