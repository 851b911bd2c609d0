//! The plants of both lab systems as pure numerics: their parameters, their nonlinear models
//! and a fixed-step RK4 simulator in SI units, time and inputs as arguments.
//!
//! The parameter types here are the only description of a plant in the workspace: the
//! configuration reads them as its `[plant.cart]` / `[plant.rotary]` tables (serde), the design
//! builds its linear models from them, the swing-up law and the drive emulator use them as
//! they are. The crate knows nothing of the configuration file or of CANopen.
//!
//! Two mechanisms stand behind the drive:
//! - [`cart`]: document 000's pendulum on a cart moved by a velocity servo (first-order lag);
//! - [`rotary`]: document 001's rotary (Furuta) pendulum on a DC motor driven by voltage.
//!
//! Documents 000 and 001 are the two lab reports these plants come from; what they are, their
//! parameters and their known mistakes are in `docs/sources.md` at the repository root.
//!
//! Both have the state vector of their document (`[x, ẋ, φ, φ̇]` and `[θ, α, θ̇, α̇]`), so
//! that the design models apply to them unchanged. [`Plant`] puts both behind one interface
//! and [`Simulator`] owns the step clock: it advances a plant to a given time in whole fixed
//! steps, so a caller that wakes up late simply runs more steps and the trajectory does not
//! depend on when it was called.
//!
//! Nothing here reads a clock or does I/O.

pub mod cart;
pub mod rotary;

pub use cart::{CartParams, CartPlant, PendulumModel};
pub use rotary::{RotaryModel, RotaryParams, RotaryPhysical, RotaryPlant, RotarySpec};

/// Dimension of both plants' state vectors.
pub const STATE_DIM: usize = 4;

/// A plant state vector in its document's order and SI units.
pub type State = [f64; STATE_DIM];

/// Advance `x` by one classical Runge–Kutta step of length `h` under `f(x) = ẋ`.
///
/// The input is held constant over the step (zero-order hold), as the drive applies it.
pub fn rk4_step(f: impl Fn(&State) -> State, x: &State, h: f64) -> State {
    let k1 = f(x);
    let k2 = f(&axpy(x, 0.5 * h, &k1));
    let k3 = f(&axpy(x, 0.5 * h, &k2));
    let k4 = f(&axpy(x, h, &k3));
    let mut next = *x;
    for i in 0..STATE_DIM {
        next[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
    next
}

fn axpy(x: &State, a: f64, y: &State) -> State {
    let mut out = *x;
    for i in 0..STATE_DIM {
        out[i] += a * y[i];
    }
    out
}

/// Linearise `f(x, u)` at `(x0, u0)` by central differences: `(A, B)` with
/// `ẋ ≈ A·(x − x0) + B·(u − u0)`.
pub fn numerical_jacobian(
    f: impl Fn(&State, f64) -> State,
    x0: &State,
    u0: f64,
    step: f64,
) -> ([[f64; STATE_DIM]; STATE_DIM], [f64; STATE_DIM]) {
    let mut a = [[0.0; STATE_DIM]; STATE_DIM];
    for j in 0..STATE_DIM {
        let mut plus = *x0;
        let mut minus = *x0;
        plus[j] += step;
        minus[j] -= step;
        let (fp, fm) = (f(&plus, u0), f(&minus, u0));
        for i in 0..STATE_DIM {
            a[i][j] = (fp[i] - fm[i]) / (2.0 * step);
        }
    }
    let (fp, fm) = (f(x0, u0 + step), f(x0, u0 - step));
    let mut b = [0.0; STATE_DIM];
    for i in 0..STATE_DIM {
        b[i] = (fp[i] - fm[i]) / (2.0 * step);
    }
    (a, b)
}

/// What one physics step ran into.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StepReport {
    /// The cart (arm) is at or beyond its travel limit: the drive must fault (EMCY 0xFF00).
    pub beyond_limit: bool,
    /// The cart struck the mechanical end stop during this step.
    pub hit_end_stop: bool,
}

impl StepReport {
    fn merge(self, other: StepReport) -> StepReport {
        StepReport {
            beyond_limit: self.beyond_limit || other.beyond_limit,
            hit_end_stop: self.hit_end_stop || other.hit_end_stop,
        }
    }
}

/// Either plant: what the drive node drives.
#[derive(Debug, Clone, PartialEq)]
pub enum Plant {
    /// Document 000: velocity-servoed cart; the input is the servo command (volt-equivalent).
    Cart(CartPlant),
    /// Document 001: Furuta pendulum; the input is the motor voltage (V).
    Rotary(RotaryPlant),
}

impl Plant {
    /// Advance by one step of `h` seconds with `input` held over the step.
    pub fn step(&mut self, input: f64, h: f64) -> StepReport {
        match self {
            Plant::Cart(p) => p.step(input, h),
            Plant::Rotary(p) => p.step(input, h),
        }
    }

    /// The state vector (document order, SI units).
    pub fn state(&self) -> State {
        match self {
            Plant::Cart(p) => p.state(),
            Plant::Rotary(p) => p.state(),
        }
    }

    /// The rate of the state now with `input` held (document order, SI units).
    pub fn derivative(&self, input: f64) -> State {
        match self {
            Plant::Cart(p) => p.derivative(input),
            Plant::Rotary(p) => p.derivative(input),
        }
    }

    /// The pendulum angle from upright, in rad.
    pub fn pendulum_angle_rad(&self) -> f64 {
        match self {
            Plant::Cart(p) => p.state()[2],
            Plant::Rotary(p) => p.state()[1],
        }
    }

    /// The cart position in m (arm angle in rad for the rotary plant).
    pub fn position(&self) -> f64 {
        self.state()[0]
    }

    /// The cart velocity in m/s (arm rate in rad/s for the rotary plant).
    pub fn velocity(&self) -> f64 {
        match self {
            Plant::Cart(p) => p.state()[1],
            Plant::Rotary(p) => p.state()[2],
        }
    }

    /// An impulsive disturbance: the pendulum's angular velocity jumps by `delta_rad_s`.
    pub fn kick(&mut self, delta_rad_s: f64) {
        match self {
            Plant::Cart(p) => p.kick(delta_rad_s),
            Plant::Rotary(p) => p.kick(delta_rad_s),
        }
    }

    /// True for the rotary plant (its input is a voltage, not a velocity command).
    pub fn is_rotary(&self) -> bool {
        matches!(self, Plant::Rotary(_))
    }
}

/// A scheduled kick, at a time counted from the release of the pendulum.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScheduledKick {
    /// Time after release, in s.
    pub at_s: f64,
    /// Jump of the pendulum's angular velocity, in rad/s.
    pub delta_rad_s: f64,
}

/// A plant with its own step clock: the `k`-th step ends at `k·h` after the start.
///
/// The clock runs from the start; until [`Simulator::release`] the pendulum is held at its
/// initial state by "a hand" and the steps leave the plant untouched. Kicks are timed from the
/// release. Callers advance the clock with [`Simulator::advance_to`] (or [`Simulator::step`]
/// after [`Simulator::steps_due`]): whenever they call, the plant sees the same steps.
#[derive(Debug, Clone, PartialEq)]
pub struct Simulator {
    plant: Plant,
    step_ns: u64,
    step_s: f64,
    steps: u64,
    released_at: Option<u64>,
    kicks: Vec<ScheduledKick>,
    next_kick: usize,
}

impl Simulator {
    /// A held plant stepped every `step_s` seconds, with kicks to apply after release.
    ///
    /// The step is rounded to whole nanoseconds so that the grid is exact in integer time. A
    /// non-finite step or one outside 1 µs..=1 s is replaced by 1 ms (the configuration
    /// validates the rate; this keeps the type total).
    pub fn new(plant: Plant, step_s: f64, mut kicks: Vec<ScheduledKick>) -> Simulator {
        kicks.retain(|k| k.at_s.is_finite() && k.delta_rad_s.is_finite());
        kicks.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
        let step_ns = if step_s.is_finite() && (1e-6..=1.0).contains(&step_s) {
            (step_s * 1e9).round() as u64
        } else {
            1_000_000
        };
        Simulator {
            plant,
            step_ns,
            step_s: step_ns as f64 * 1e-9,
            steps: 0,
            released_at: None,
            kicks,
            next_kick: 0,
        }
    }

    /// The fixed step, in s.
    pub fn step_s(&self) -> f64 {
        self.step_s
    }

    /// Steps taken since the start.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Time since the start, in s.
    pub fn time_s(&self) -> f64 {
        self.steps as f64 * self.step_s
    }

    /// Time since the release, in s (`None` while held).
    pub fn time_since_release_s(&self) -> Option<f64> {
        self.released_at
            .map(|k| self.steps.saturating_sub(k) as f64 * self.step_s)
    }

    /// Whether the hand has let go.
    pub fn is_released(&self) -> bool {
        self.released_at.is_some()
    }

    /// Let go of the pendulum: the next step moves it. Idempotent.
    pub fn release(&mut self) {
        if self.released_at.is_none() {
            self.released_at = Some(self.steps);
        }
    }

    /// The plant.
    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    /// The rate of the plant's state now with `input` held: zero while the hand holds it.
    pub fn derivative(&self, input: f64) -> State {
        if self.is_released() {
            self.plant.derivative(input)
        } else {
            [0.0; STATE_DIM]
        }
    }

    /// The plant, mutably (to change a parameter or inject a disturbance).
    pub fn plant_mut(&mut self) -> &mut Plant {
        &mut self.plant
    }

    /// The end of step `k` (counted from 1), as time since the start.
    pub fn step_end(&self, k: u64) -> std::time::Duration {
        std::time::Duration::from_nanos(k.saturating_mul(self.step_ns))
    }

    /// How many whole steps remain before `elapsed` after the start, in exact integer time.
    pub fn steps_due_at(&self, elapsed: std::time::Duration) -> u64 {
        let total = elapsed.as_nanos() / u128::from(self.step_ns);
        u64::try_from(total)
            .unwrap_or(u64::MAX)
            .saturating_sub(self.steps)
    }

    /// How many whole steps remain before `elapsed_s` seconds after the start.
    pub fn steps_due(&self, elapsed_s: f64) -> u64 {
        if !elapsed_s.is_finite() || elapsed_s <= 0.0 {
            return 0;
        }
        // A small tolerance so that t = k·h computed elsewhere in floating point counts as k.
        let target = (elapsed_s / self.step_s + 1e-9).floor();
        if target <= self.steps as f64 {
            0
        } else {
            (target as u64).saturating_sub(self.steps)
        }
    }

    /// Take one step with `input` held over it; kicks due at its start are applied first.
    pub fn step(&mut self, input: f64) -> StepReport {
        let Some(since) = self.time_since_release_s() else {
            self.steps += 1;
            return StepReport::default();
        };
        while let Some(kick) = self.kicks.get(self.next_kick) {
            if kick.at_s > since + 0.5 * self.step_s {
                break;
            }
            self.plant.kick(kick.delta_rad_s);
            self.next_kick += 1;
        }
        let report = self.plant.step(input, self.step_s);
        self.steps += 1;
        report
    }

    /// Step up to `elapsed_s` after the start with a constant `input`; the merged report.
    pub fn advance_to(&mut self, elapsed_s: f64, input: f64) -> StepReport {
        let mut report = StepReport::default();
        for _ in 0..self.steps_due(elapsed_s) {
            report = report.merge(self.step(input));
        }
        report
    }
}

#[cfg(test)]
mod test {
    use super::*;

    #[test]
    fn rk4_integrates_exponential_to_fourth_order() {
        // ẋ = −x from 1 for 1 s: error of RK4 with h = 0.1 is about 1e-7, with h = 0.05 sixteen
        // times smaller.
        let run = |h: f64| {
            let mut x = [1.0, 0.0, 0.0, 0.0];
            let n = (1.0 / h).round() as usize;
            for _ in 0..n {
                x = rk4_step(|s| [-s[0], 0.0, 0.0, 0.0], &x, h);
            }
            (x[0] - (-1.0f64).exp()).abs()
        };
        let (e1, e2) = (run(0.1), run(0.05));
        assert!(e1 < 1e-6, "{e1}");
        let order = (e1 / e2).log2();
        assert!((order - 4.0).abs() < 0.1, "order {order}");
    }

    /// Document 000's cart at `angle_rad`, stepped at 1 kHz, with `kicks`.
    fn cart_simulator(angle_rad: f64, kicks: Vec<ScheduledKick>) -> Simulator {
        let plant = CartPlant::new(CartParams::document_000(), [0.0, 0.0, angle_rad, 0.0]);
        Simulator::new(Plant::Cart(plant), 1e-3, kicks)
    }

    #[test]
    fn held_plant_does_not_move_and_kicks_count_from_release() {
        let kicks = vec![ScheduledKick {
            at_s: 0.010,
            delta_rad_s: 1.0,
        }];
        let mut sim = cart_simulator(5f64.to_radians(), kicks);
        let before = sim.plant().state();
        assert_eq!(sim.advance_to(1.0, 1.0), StepReport::default());
        assert_eq!(sim.plant().state(), before, "held by the hand");
        assert_eq!(sim.steps(), 1000);
        assert_eq!(sim.time_since_release_s(), None);
        sim.release();
        sim.advance_to(1.0105, 0.0);
        assert_eq!(sim.steps(), 1010);
        assert_eq!(sim.time_since_release_s(), Some(10.0 * 1e-3));
        let angle = sim.plant().pendulum_angle_rad();
        assert!(angle > before[2], "falls once released");
        // The kick at 10 ms after release has not happened yet; it comes with the next step.
        let rate_before = sim.plant().state()[3];
        sim.advance_to(1.011, 0.0);
        assert!(sim.plant().state()[3] - rate_before > 0.99);
    }

    #[test]
    fn late_catch_up_gives_the_same_trajectory() {
        let kicks = vec![ScheduledKick {
            at_s: 0.05,
            delta_rad_s: -0.3,
        }];
        let mut regular = cart_simulator(2f64.to_radians(), kicks);
        let mut late = regular.clone();
        regular.release();
        late.release();
        // One caller wakes every millisecond, the other at irregular, late instants.
        for k in 1..=200 {
            regular.advance_to(k as f64 * 1e-3, 0.2);
        }
        for t in [0.0137, 0.0138, 0.05, 0.1234, 0.2] {
            late.advance_to(t, 0.2);
        }
        assert_eq!(regular.steps(), 200);
        assert_eq!(regular.plant().state(), late.plant().state());
    }

    #[test]
    fn kicks_apply_at_their_time_after_release() {
        let kicks = vec![ScheduledKick {
            at_s: 0.01,
            delta_rad_s: 1.0,
        }];
        let mut sim = cart_simulator(0.0, kicks);
        sim.advance_to(0.5, 0.0);
        sim.release();
        sim.advance_to(0.51, 0.0);
        // Upright at rest is an equilibrium: nothing moved before the kick.
        assert_eq!(sim.plant().state(), [0.0; 4]);
        sim.advance_to(0.511, 0.0);
        let omega = sim.plant().state()[3];
        assert!((omega - 1.0).abs() < 1e-3, "{omega}");
    }
}
