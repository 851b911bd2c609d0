//! The CANopen master, sans I/O: the boot of the rig, then the control loop until its stop.
//!
//! [`Master`] is a pure state machine in the shape of the slave core: [`Master::handle`] for a
//! received frame, [`Master::poll`] for the timers, no later than [`Master::next_deadline`];
//! each returns [`Action`]s — frames to send, telemetry rows, log lines, and at last the end of
//! the run with its [`Report`] (or the boot failure). Time `t` is the time since the start of
//! the run, passed in; the master never reads a clock, never touches a bus and never spawns
//! anything. The node loop ([`crate::node`]) is the shell that moves frames and timers between
//! a bus and this.
//!
//! * [`boot`] — the boot steps (await node, check device type and identity, configure, start).
//! * [`sdo`] — the SDO client: transfers of any length with timeout and retry.
//! * [`nodes`] — what the master knows of each node; receive counters; receive filters.
//! * [`stop`] — the one owner of the stop: first cause wins, then the linger.
//! * `run` — the cyclic phase: SYNC on the absolute grid, the compute deadline, supervision,
//!   a rebooted drive configured again; the control step itself is [`crate::control::step`].

pub mod boot;
pub mod configure;
pub mod nodes;
mod run;
pub mod sdo;
pub mod stop;
#[cfg(test)]
mod tests;

use std::time::Duration;

use protocol::NodeId;
use protocol::catalogue::{Catalogue, Message};
use protocol::heartbeat::{HeartbeatRepr, NmtState};
use protocol::nmt::{NmtCommand, NmtRepr};
use tracing::Level;

use crate::control::supervisor::StopCause;
use crate::plan::Plan;
use crate::telemetry::Row;
use boot::{Boot, Expectations, Progress};
pub use boot::{DeviceFacts, StepError};
use run::Run;
use sdo::SdoClient;

pub use boot::BootStep;
pub use nodes::{NodeEvent, NodeTable, RxCounters, filters};
pub use sdo::SdoError;

/// An error that ends the boot, naming node and step.
#[derive(Debug, thiserror::Error)]
pub enum MasterError {
    #[error("node {node}: await node: no boot-up or heartbeat within {timeout_ms} ms")]
    NoBoot { node: u8, timeout_ms: u32 },
    #[error("node {node}: {step}: {error}")]
    Step {
        node: u8,
        step: BootStep,
        error: StepError,
    },
    #[error("bus {iface}: {source}")]
    Bus { iface: String, source: bus::Error },
}

/// How a run is to be conducted.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Stop (as requested) after this much loop time since balancing started.
    pub duration: Option<Duration>,
    /// Do everything except enabling the drive; log the commands that would be sent.
    pub dry_run: bool,
    /// What the device descriptions say of the nodes (their PDO counts).
    pub devices: DeviceFacts,
    /// Run this identification experiment instead of balancing (the pendulum hanging).
    pub identify: Option<crate::identify::experiment::ExperimentSpec>,
}

/// What a run ended with.
#[derive(Debug, Clone, PartialEq)]
pub struct Report {
    /// Why the loop stopped.
    pub stop: StopCause,
    /// Control cycles run (SYNCs sent).
    pub cycles: u64,
    /// Cycles in which the command was computed at the deadline without both encoders.
    pub late_cycles: u64,
    /// Receive counters.
    pub rx: RxCounters,
    /// Time from the start of the run to balancing (or swing-up) starting: loop time 0.
    pub boot_time: Option<Duration>,
    /// The identification experiment's record (empty when the run balanced).
    pub experiment: Vec<crate::identify::experiment::Row>,
    /// How the predictive law solved (None: the law was not predictive).
    pub mpc: Option<crate::telemetry::MpcCounts>,
    /// The loop's reaction to the frames that completed cycles, as the node shell timed it on
    /// the bus's clock (None: no cycle was computed on a frame, or no shell timed it).
    pub reaction: Option<Box<crate::telemetry::ReactionTimes>>,
}

/// Something the master asks its shell to do, in order.
#[derive(Debug)]
pub enum Action<F> {
    /// Send this frame.
    Send(F),
    /// Record this telemetry row.
    Record(Row),
    /// Log this line.
    Log(Level, String),
    /// The run is over.
    End(Result<Report, MasterError>),
}

/// The actions of one call, in order (drained from the master's buffer, which keeps its
/// allocation from call to call).
pub type Actions<'a, F> = std::vec::Drain<'a, Action<F>>;

/// Node IDs the controller works with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Ids {
    pub controller: NodeId,
    pub drive: NodeId,
    pub cart: NodeId,
    pub pendulum: NodeId,
}

impl Ids {
    /// The nodes of `cat`.
    pub fn of(cat: &Catalogue) -> Ids {
        Ids {
            controller: cat.nodes.master,
            drive: cat.nodes.drive,
            cart: cat.nodes.cart_encoder,
            pendulum: cat.nodes.pendulum_encoder,
        }
    }
}

/// The master's own heartbeat producer.
#[derive(Debug, Clone)]
struct Producer<F> {
    frame: F,
    period: Duration,
    /// `Some`: the beats after the first stay on `phase + j·period` (the catalogue's
    /// `heartbeat.phase_ms`); `None`: one period apart from the first.
    phase: Option<Duration>,
    next: Option<Duration>,
}

impl<F: Clone> Producer<F> {
    fn start(&mut self, t: Duration, out: &mut Out<F>) {
        out.send(self.frame.clone());
        self.next = Some(self.after(t));
    }

    /// The next beat after one at `t`: one period on, or the first point of the phase's grid
    /// at least one period on.
    fn after(&self, t: Duration) -> Duration {
        let one_on = t + self.period;
        match self.phase {
            Some(phase) => protocol::heartbeat::next_on_grid(
                one_on.saturating_sub(Duration::from_nanos(1)),
                self.period,
                phase,
            ),
            None => one_on,
        }
    }

    /// Send the heartbeat when due; one that is late does not bunch up the following ones.
    fn poll(&mut self, t: Duration, out: &mut Out<F>) {
        let Some(next) = self.next.filter(|&n| t >= n) else {
            return;
        };
        out.send(self.frame.clone());
        let mut next = next + self.period;
        if next <= t {
            next = self.after(t);
        }
        self.next = Some(next);
    }
}

/// The actions of one call, and the frames the SDO client and the boot add.
#[derive(Debug)]
struct Out<F> {
    actions: Vec<Action<F>>,
    frames: Vec<F>,
}

impl<F> Out<F> {
    fn send(&mut self, frame: F) {
        self.flush();
        self.actions.push(Action::Send(frame));
    }

    fn log(&mut self, level: Level, message: String) {
        self.flush();
        self.actions.push(Action::Log(level, message));
    }

    fn push(&mut self, action: Action<F>) {
        self.flush();
        self.actions.push(action);
    }

    /// Move the frames collected by the helpers into the actions, in order.
    fn flush(&mut self) {
        self.actions.extend(self.frames.drain(..).map(Action::Send));
    }
}

/// Where the master is.
#[derive(Debug)]
enum Stage {
    Boot(Boot),
    Run(Box<Run>),
    Ended,
}

/// What the master shares between the boot and the run.
#[derive(Debug)]
struct Shared<F> {
    cat: Catalogue,
    ids: Ids,
    iface: String,
    table: NodeTable,
    rx: RxCounters,
    sdo: SdoClient,
    heartbeat: Producer<F>,
}

/// The CANopen master of the rig (see the module docs).
#[derive(Debug)]
pub struct Master<F> {
    shared: Shared<F>,
    stage: Stage,
    /// What the run starts from, until it starts.
    setup: Option<run::Setup>,
    /// A stop was requested before the run started.
    stop_requested: bool,
    /// A frame handed over by [`Master::receive`] completed the cycle's inputs: the next
    /// timers compute the command.
    compute_pending: bool,
    out: Out<F>,
}

impl<F: embedded_can::Frame + Clone> Master<F> {
    /// A master about to boot the rig of `config` with `plan`, on the bus called `iface`.
    pub fn new(config: &rig::Config, plan: Plan, options: RunOptions, iface: &str) -> Master<F> {
        let cat = config.catalogue;
        let ids = Ids::of(&cat);
        let timing = &config.timing;
        let heartbeat_period = Duration::from_millis(timing.heartbeat_period_ms.into());
        let tasks = boot::tasks(
            config,
            &plan,
            &Expectations::of(&config.devices),
            &options.devices,
        );
        let own = HeartbeatRepr {
            node: ids.controller,
            state: NmtState::Operational,
        };
        Master {
            shared: Shared {
                ids,
                iface: iface.to_owned(),
                table: NodeTable::new(&[ids.drive, ids.cart, ids.pendulum]),
                rx: RxCounters::default(),
                sdo: SdoClient::new(Duration::from_millis(timing.sdo_timeout_ms.into())),
                heartbeat: Producer {
                    frame: own.to_frame(),
                    period: heartbeat_period,
                    phase: cat
                        .heartbeat
                        .phase_ms
                        .map(|ms| Duration::from_millis(ms.into())),
                    next: None,
                },
                cat,
            },
            stage: Stage::Boot(Boot::new(
                tasks,
                timing.boot_timeout_ms,
                2 * heartbeat_period,
            )),
            setup: Some(run::Setup::new(config, plan, &options, ids)),
            stop_requested: false,
            compute_pending: false,
            out: Out {
                actions: Vec::new(),
                frames: Vec::new(),
            },
        }
    }

    /// Whether the nodes are started and the loop runs.
    pub fn is_running(&self) -> bool {
        matches!(self.stage, Stage::Run(_))
    }

    /// Return the receive counters.
    pub fn rx(&self) -> RxCounters {
        self.shared.rx
    }

    /// Return the stop's cause, once the run is stopping.
    pub fn stop_cause(&self) -> Option<StopCause> {
        match &self.stage {
            Stage::Run(run) => run.stop_cause().cloned(),
            _ => None,
        }
    }

    /// Handle `frame`, received at `t`; then the timers due at `t`.
    pub fn handle(&mut self, t: Duration, frame: &F) -> Actions<'_, F> {
        self.deliver(t, frame);
        self.timers(t);
        self.take()
    }

    /// Handle `frame`, received at `t`, leaving the timers to the next [`Master::handle`] or
    /// [`Master::poll`]: for a shell that hands over every frame that arrived while it was not
    /// running before it lets the timers act on the time that passed.
    pub fn receive(&mut self, t: Duration, frame: &F) -> Actions<'_, F> {
        self.deliver(t, frame);
        self.take()
    }

    /// `frame`, received at `t`, to the node table, the SDO client and the stage.
    fn deliver(&mut self, t: Duration, frame: &F) {
        let s = &mut self.shared;
        let message = s.rx.classify(&s.cat, frame);
        let event = s.table.observe(t, &message);
        let out = &mut self.out;
        // An SDO response goes to the client whole: a segment's data is not in the message.
        let done = match message {
            Message::SdoResponse { node, .. } => {
                s.sdo.on_response(t, node, frame.data(), &mut out.frames)
            }
            _ => None,
        };
        match &mut self.stage {
            Stage::Boot(boot) => {
                let progress = match (&message, done) {
                    (_, Some(done)) => boot.on_done(t, done, &mut s.sdo, &mut out.frames),
                    (Message::SdoResponse { .. }, None) => Progress::Pending,
                    _ => boot.on_event(t, event, &s.table, &mut s.sdo, &mut out.frames),
                };
                self.advance(t, progress);
            }
            Stage::Run(run) => {
                if let Some(done) = done {
                    run.on_done(t, &done, s, out);
                }
                self.compute_pending |= run.on_frame(t, &message, event, s, out);
            }
            Stage::Ended => {}
        }
    }

    /// Run the timers due at `t`.
    pub fn poll(&mut self, t: Duration) -> Actions<'_, F> {
        self.timers(t);
        self.take()
    }

    /// Stop the run as requested (SIGINT, SIGTERM) at `t`; before the run starts, the run
    /// stops as soon as it starts.
    pub fn request_stop(&mut self, t: Duration) -> Actions<'_, F> {
        match &mut self.stage {
            Stage::Run(run) => {
                run.stop_for(StopCause::Requested, "stop requested", &mut self.out);
                self.timers(t);
            }
            Stage::Boot(_) => self.stop_requested = true,
            Stage::Ended => {}
        }
        self.take()
    }

    /// The bus failed to receive at `t`: a boot failure, or a safe stop (the end at once when
    /// the bus is gone for good); then the timers due at `t`.
    pub fn recv_failed(&mut self, t: Duration, error: bus::Error) -> Actions<'_, F> {
        self.bus_failed(t, error, "bus failure: safe stop");
        self.timers(t);
        self.take()
    }

    /// A frame of the last actions could not be sent at `t`: as [`Master::recv_failed`],
    /// without running the timers.
    pub fn send_failed(&mut self, t: Duration, error: bus::Error) -> Actions<'_, F> {
        self.bus_failed(t, error, "send failed: safe stop");
        self.take()
    }

    /// When [`Master::poll`] must run next; `None` once the run is over.
    pub fn next_deadline(&self) -> Option<Duration> {
        let own = self.shared.heartbeat.next;
        let sdo = self.shared.sdo.next_deadline();
        let stage = match &self.stage {
            Stage::Boot(boot) => boot.next_deadline(),
            Stage::Run(run) => Some(run.next_deadline()),
            Stage::Ended => return None,
        };
        [own, sdo, stage].into_iter().flatten().min()
    }

    fn bus_failed(&mut self, t: Duration, error: bus::Error, what: &str) {
        let _ = t;
        match &mut self.stage {
            Stage::Boot(_) => self.end(Err(MasterError::Bus {
                iface: self.shared.iface.clone(),
                source: error,
            })),
            Stage::Run(run) => {
                let reason = error.to_string();
                run.stop_for(StopCause::BusFailure { reason }, what, &mut self.out);
                if error.is_fatal() {
                    let report = run.end_now(&self.shared, &mut self.out);
                    self.end(Ok(report));
                }
            }
            Stage::Ended => {}
        }
    }

    /// The timers at `t`: our heartbeat, then the stage's.
    fn timers(&mut self, t: Duration) {
        let compute_now = std::mem::take(&mut self.compute_pending);
        if matches!(self.stage, Stage::Ended) {
            return;
        }
        let s = &mut self.shared;
        s.heartbeat.poll(t, &mut self.out);
        match &mut self.stage {
            Stage::Boot(boot) => {
                let mut done = Vec::new();
                s.sdo.poll(t, &mut self.out.frames, &mut done);
                let mut progress = boot.poll(t, &s.table, &mut self.out.frames);
                for d in done {
                    if matches!(progress, Progress::Pending) {
                        progress = boot.on_done(t, d, &mut s.sdo, &mut self.out.frames);
                    }
                }
                self.advance(t, progress);
            }
            Stage::Run(run) => {
                if let Some(report) = run.tick(t, compute_now, s, &mut self.out) {
                    self.end(Ok(report));
                }
            }
            Stage::Ended => {}
        }
    }

    /// Move the boot on as `progress` says.
    fn advance(&mut self, t: Duration, progress: Progress) {
        let Stage::Boot(boot) = &mut self.stage else {
            return;
        };
        let s = &mut self.shared;
        let progress = match progress {
            Progress::Present => {
                self.out.log(
                    Level::INFO,
                    format!("all nodes present after {} ms", t.as_millis()),
                );
                // Our own heartbeat first, so that the drive's consumer starts watching us.
                s.heartbeat.start(t, &mut self.out);
                boot.begin(t, &mut s.sdo, &mut self.out.frames)
            }
            other => other,
        };
        match progress {
            Progress::Pending | Progress::Present => {}
            Progress::Failed(error) => self.end(Err(error)),
            Progress::Done => {
                let ids = s.ids;
                for node in [ids.cart, ids.pendulum, ids.drive] {
                    let nmt = NmtRepr {
                        command: NmtCommand::Start,
                        target: Some(node),
                    };
                    self.out.send(nmt.to_frame());
                }
                let setup = self.setup.take().expect("the run starts once");
                let mut run = Run::start(t, setup);
                if self.stop_requested {
                    run.stop_for(StopCause::Requested, "stop requested", &mut self.out);
                }
                self.stage = Stage::Run(Box::new(run));
            }
        }
    }

    fn end(&mut self, result: Result<Report, MasterError>) {
        self.out.push(Action::End(result));
        self.stage = Stage::Ended;
    }

    fn take(&mut self) -> Actions<'_, F> {
        self.out.flush();
        self.out.actions.drain(..)
    }
}
