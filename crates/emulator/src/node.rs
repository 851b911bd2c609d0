//! The node interface: what the shell calls, what a call produces.

use std::fmt;
use std::time::Duration;

use bus::{Filter, Frame};
use protocol::plant_link::PlantState;

/// What one node call produced, in order. A loop reuses one output for every call.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeOutput<F = Frame> {
    /// Frames for the control bus.
    pub control: Vec<F>,
    /// True plant states for the plant link, each with the node time it belongs to and the
    /// rig block it is the state of (0 for a node that serves one rig alone; [`crate::Rigs`]
    /// sets each rig's block), which picks its plant-link ID
    /// ([`protocol::plant_link::plant_state_id`]).
    pub plant_link: Vec<(Duration, PlantState, u8)>,
    /// What the shell logs.
    pub events: Vec<LogEvent>,
}

impl<F> Default for NodeOutput<F> {
    fn default() -> Self {
        NodeOutput {
            control: Vec::new(),
            plant_link: Vec::new(),
            events: Vec::new(),
        }
    }
}

impl<F> NodeOutput<F> {
    /// Empty, keeping the buffers.
    pub fn clear(&mut self) {
        self.control.clear();
        self.plant_link.clear();
        self.events.clear();
    }
}

/// Something a node reports for the shell to log, beyond its frames (what the CANopen core
/// tells the device application is `slave::Event`, a different thing).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LogEvent {
    /// The node entered a fault and announced it with this EMCY error code.
    Fault {
        /// The EMCY error code.
        code: u16,
    },
}

impl fmt::Display for LogEvent {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LogEvent::Fault { code } => write!(f, "fault, EMCY {code:#06x}"),
        }
    }
}

/// An emulated device (or a set of them in one process) as the shell drives it.
///
/// Pure: the node never reads a clock and never does I/O. `now` is the time since the loop
/// started, on the control bus's clock; every call appends what it produced to `out`.
pub trait Node {
    /// What the node reports at exit besides the shell's counters.
    type Report: fmt::Display;

    /// The name of the program, for the log ("drive emulator").
    const NAME: &'static str;

    /// The control-bus frames it receives.
    fn control_filters(&self) -> Vec<Filter>;

    /// The plant-link frames it receives (none: it only publishes there, or not at all).
    fn plant_link_filters(&self) -> Vec<Filter> {
        Vec::new()
    }

    /// Power on at `now`: the boot-up messages.
    fn boot(&mut self, now: Duration, out: &mut NodeOutput);

    /// Process a control-bus frame received at `now`.
    fn handle(&mut self, now: Duration, frame: &Frame, out: &mut NodeOutput);

    /// Process a plant-link frame whose state was true at `now`: its stamp, or its receipt
    /// when it carries none.
    fn handle_plant_link(&mut self, now: Duration, frame: &Frame, out: &mut NodeOutput) {
        let _ = (now, frame, out);
    }

    /// Run the timers due at `now`.
    fn poll(&mut self, now: Duration, out: &mut NodeOutput);

    /// When [`Node::poll`] must next run; `None` while no timer runs.
    fn next_deadline(&self) -> Option<Duration>;

    /// Power down at `now`: the last words.
    fn shutdown(&mut self, now: Duration, out: &mut NodeOutput) {
        let _ = (now, out);
    }

    /// What it counted, for the log at exit.
    fn report(&self) -> Self::Report;

    /// The node owns the plant, and samplers in the same process ask it for the state at
    /// their instants ([`crate::TruthSource::Serve`]): step the physics only when a call comes
    /// (a frame, a timer, a sampler's request) and publish the newest state at every call, so
    /// that the state at a sampling instant is the one a call at that instant published.
    fn step_on_demand(&mut self) {}

    /// True if the node samples the true plant state while it handles `frame`.
    fn samples_on(&self, frame: &Frame) -> bool {
        let _ = frame;
        false
    }

    /// How long past a sampling instant the node may wait for plant states the plant link
    /// still owes that instant (a drive running behind), before it samples what it has: the
    /// delay its answers may take. Zero: never waits.
    fn plant_link_wait(&self) -> Duration {
        Duration::ZERO
    }

    /// True if [`Node::poll`] may sample the true plant state.
    fn samples_on_poll(&self) -> bool {
        false
    }

    /// Take the true plant state of the instant `at` (node time), from a
    /// [`crate::truth::PlantSampler`].
    fn take_plant_state(&mut self, at: Duration, state: &PlantState) {
        let _ = (at, state);
    }
}
