//! The run phase: the cyclic exchange with the started nodes until the stop ends it (pure).
//!
//! One cycle: SYNC on the absolute grid `t0 + k·Ts` (a late SYNC goes out late, the next one is
//! on time again); the cycle's encoder TPDOs (and the drive's) become measurements; as soon as
//! both encoders have answered — or at the compute deadline, half a period after the SYNC —
//! the control step computes and the drive's RPDO (controlword + target) goes out. Before each
//! SYNC: heartbeat supervision, the enable timeout, the run's duration, and the stop's end.
//! A drive that reboots is configured again and enabled again when `controller.re_enable`
//! allows it, the loop going on meanwhile; an encoder that reports pre-operational while the
//! drive is enabled gets its NMT start again.

use std::time::Duration;

use protocol::NodeId;
use protocol::catalogue::{EncoderScaling, Message};
use protocol::cia402::{self, Controlword};
use protocol::heartbeat::NmtState;
use protocol::nmt::{NmtCommand, NmtRepr};
use protocol::sync::SyncRepr;
use tracing::Level;

use super::configure::{Configure, ConfigureError};
use super::nodes::NodeEvent;
use super::sdo::Done;
use super::stop::Stop;
use super::{Ids, Out, Report, RunOptions, Shared, boot};
use crate::commission::Tally;
use crate::control::reference::Reference;
use crate::control::step::{Command, ControlStep, Measurement, Phase};
use crate::control::supervisor::{Limits, StopCause};
use crate::control::swing_up::SwingUp;
use crate::plan::Plan;

/// What the run starts from (computed from the configuration before the boot).
#[derive(Debug, Clone)]
pub(super) struct Setup {
    control: ControlStep,
    period: Duration,
    heartbeat_timeout: Duration,
    enable_timeout_ms: u32,
    linger_cycles: u32,
    duration: Option<Duration>,
    dry_run: bool,
    re_enable: bool,
    position_from_drive: bool,
    /// The drive's configuration, run again after it rebooted.
    drive_configuration: Configure,
    ids: Ids,
    /// The COB-ID the SYNC goes out on (the catalogue's).
    sync_cob_id: protocol::id::CobId,
    /// SYNCs on whole multiples of the period of the node's clock.
    sync_on_clock_grid: bool,
}

impl Setup {
    pub(super) fn new(config: &rig::Config, plan: Plan, options: &RunOptions, ids: Ids) -> Setup {
        let c = &config.controller;
        let timing = &config.timing;
        let position_from_drive = c.position_source == rig::PositionSource::Drive;
        let sources = [
            if position_from_drive {
                ids.drive.get()
            } else {
                ids.cart.get()
            },
            ids.pendulum.get(),
        ];
        let limits = Limits {
            stale_cycles: c.stale_cycles,
            angle_limit_deg: c.angle_limit_deg,
            soft_limit: c.soft_limit,
        };
        let swing = plan
            .swing_up
            .then(|| swing_up_for(config, plan.sample_period_s));
        let [drive_plan, _, _] = boot::plans(config, &plan, &options.devices);
        // Tagged past every boot task: the boot's transfers are all done by then.
        let drive_configuration = Configure::new(drive_plan, u32::MAX);
        let control = ControlStep::new(
            plan,
            Reference::from_scenario(&config.scenario),
            limits,
            sources,
            swing,
            options.dry_run,
        );
        Setup {
            control: match options.identify {
                Some(spec) => control.with_experiment(spec),
                None => control,
            },
            period: Duration::from_secs_f64(timing.sample_period_s),
            heartbeat_timeout: Duration::from_millis(timing.heartbeat_timeout_ms.into()),
            enable_timeout_ms: timing.enable_timeout_ms,
            // How many cycles the drive gets to come to rest after a stop.
            linger_cycles: (0.5 / timing.sample_period_s).ceil() as u32,
            duration: options.duration,
            dry_run: options.dry_run,
            re_enable: c.re_enable,
            position_from_drive,
            drive_configuration,
            ids,
            sync_cob_id: config.catalogue.sync.cob_id,
            sync_on_clock_grid: timing.sync_on_clock_grid,
        }
    }
}

/// The swing-up controller of the configured plant.
fn swing_up_for(config: &rig::Config, sample_period_s: f64) -> SwingUp {
    let swing = match config.plant.kind {
        rig::PlantKind::Cart => SwingUp::cart(&config.plant.cart),
        rig::PlantKind::Rotary => SwingUp::rotary(&config.plant.rotary.params()),
    };
    // The period was validated with the configuration; keep the default on the impossible error.
    swing
        .clone()
        .with_sample_period_s(sample_period_s)
        .unwrap_or(swing)
}

/// The SI position an encoder count stands for: the middle of its count interval.
///
/// An encoder reports `k` for every position in `[k, k + 1)` counts (it floors), so `k` itself
/// is biased by half a count; near an unstable equilibrium that bias is not harmless — the
/// estimator explains a constant tilt with dynamics and the loop settles off its reference.
fn reconstruct(scaling: EncoderScaling, counts: i32) -> f64 {
    (f64::from(counts) + 0.5) * scaling.si_per_count()
}

/// The cyclic phase.
#[derive(Debug, Clone)]
pub(super) struct Run {
    s: Setup,
    stop: Stop,
    next_sync: Duration,
    sync_counter: u8,
    sync_sent_at: Duration,
    cycles: u64,
    late_cycles: u64,
    /// The predictive law's marks over the run.
    mpc: crate::telemetry::MpcTally,
    /// This cycle's compute deadline while the loop waits for the encoders.
    compute_deadline: Option<Duration>,
    enable_deadline: Duration,
    boot_time: Option<Duration>,
    /// The next transfer of the drive's configuration while it is configured again.
    reconfiguring: bool,
}

impl Run {
    /// The nodes were started at `t`.
    pub(super) fn start(t: Duration, s: Setup) -> Run {
        let first_sync = t + s.period;
        let first_sync = match (s.sync_on_clock_grid, s.period.as_nanos()) {
            (true, period) if period > 0 => {
                let half = period / 2;
                let at =
                    (first_sync.as_nanos().saturating_sub(half)).div_ceil(period) * period + half;
                Duration::from_nanos(u64::try_from(at).unwrap_or(u64::MAX))
            }
            _ => first_sync,
        };
        Run {
            stop: Stop::new(s.linger_cycles),
            next_sync: first_sync,
            sync_counter: 0,
            sync_sent_at: t,
            cycles: 0,
            late_cycles: 0,
            mpc: crate::telemetry::MpcTally::default(),
            compute_deadline: None,
            enable_deadline: t + Duration::from_millis(s.enable_timeout_ms.into()),
            boot_time: None,
            reconfiguring: false,
            s,
        }
    }

    pub(super) fn stop_cause(&self) -> Option<&StopCause> {
        self.stop.cause()
    }

    pub(super) fn next_deadline(&self) -> Duration {
        self.compute_deadline
            .map_or(self.next_sync, |d| d.min(self.next_sync))
    }

    /// Stop for `cause` unless already stopping (logged as `what`).
    pub(super) fn stop_for<F>(&mut self, cause: StopCause, what: &str, out: &mut Out<F>) {
        let line = format!("{what}: {cause}");
        if self.stop.request(cause) {
            out.log(Level::WARN, line);
        }
    }

    /// The report of a run that ends now (the bus is gone).
    pub(super) fn end_now<F>(&mut self, shared: &Shared<F>, out: &mut Out<F>) -> Report {
        let cause = self.stop.end_now(StopCause::Requested);
        self.report(cause, shared, out)
    }

    fn report<F>(&self, stop: StopCause, shared: &Shared<F>, out: &mut Out<F>) -> Report {
        out.log(
            Level::INFO,
            format!("loop ended: {stop} after {} cycles", self.cycles),
        );
        Report {
            stop,
            cycles: self.cycles,
            late_cycles: self.late_cycles,
            rx: shared.rx,
            boot_time: self.boot_time,
            experiment: self.s.control.experiment_rows().to_vec(),
            mpc: self.mpc.counts(),
            reaction: None,
        }
    }

    /// A classified frame received at `t`; true when the cycle's command is to be computed now
    /// (both encoders in before the deadline).
    pub(super) fn on_frame<F: embedded_can::Frame + Clone>(
        &mut self,
        t: Duration,
        message: &Message,
        event: Option<NodeEvent>,
        shared: &mut Shared<F>,
        out: &mut Out<F>,
    ) -> bool {
        let ids = self.s.ids;
        let control = &mut self.s.control;
        let enabling = control.phase() == Phase::Enabling;
        // A node that missed its NMT start (a lost frame) reports pre-operational: start it
        // again (not a drive that is still being configured).
        let restart = match *message {
            Message::Heartbeat(hb)
                if hb.state == NmtState::PreOperational
                    && enabling
                    && !(hb.node == ids.drive && self.reconfiguring) =>
            {
                Some(hb.node)
            }
            _ => None,
        };
        let mut rebooted = None;
        let cause = match event {
            Some(NodeEvent::BootUp(node)) if node == ids.drive && self.s.re_enable => {
                rebooted = Some(node);
                None
            }
            Some(NodeEvent::BootUp(node)) => Some(StopCause::NodeRebooted { node: node.get() }),
            Some(NodeEvent::Emergency { node, code }) => Some(StopCause::Emergency {
                node: node.get(),
                code,
            }),
            None => self.on_message(message, shared),
        };
        if let Some(cause) = cause {
            self.stop_for(cause, "safe stop", out);
        }
        if let Some(node) = restart {
            out.log(
                Level::DEBUG,
                format!(
                    "node {}: still pre-operational: NMT start again",
                    node.get()
                ),
            );
            out.send(start(node));
        }
        if let Some(node) = rebooted.filter(|_| !self.stop.is_stopping()) {
            out.log(
                Level::WARN,
                format!(
                    "node {}: drive rebooted: configuring and enabling it again (controller.re_enable)",
                    node.get()
                ),
            );
            self.s.control.restart_enabling();
            shared.sdo.cancel(node);
            self.enable_deadline = t + Duration::from_millis(self.s.enable_timeout_ms.into());
            if let Some(cause) = self.reconfigure(t, shared, out) {
                self.stop_for(cause, "safe stop", out);
            }
        }
        let compute_now = self.compute_deadline.is_some() && self.s.control.both_fresh();
        if compute_now {
            self.compute_deadline = None;
        }
        compute_now
    }

    /// A message that is no node event: a measurement.
    fn on_message<F: embedded_can::Frame + Clone>(
        &mut self,
        message: &Message,
        shared: &Shared<F>,
    ) -> Option<StopCause> {
        let scaling = &shared.cat.scaling;
        let m = match *message {
            Message::CartEncoder { position } if !self.s.position_from_drive => {
                Measurement::Position {
                    counts: i64::from(position),
                    si: reconstruct(scaling.cart_encoder, position),
                }
            }
            Message::DrivePosition { position_actual } if self.s.position_from_drive => {
                Measurement::Position {
                    counts: i64::from(position_actual),
                    si: f64::from(position_actual) * scaling.drive_position_per_unit,
                }
            }
            Message::PendulumEncoder { position } => Measurement::Angle {
                counts: i64::from(position),
                si: reconstruct(scaling.pendulum_encoder, position),
            },
            Message::DriveStatus {
                statusword,
                velocity_actual,
            } => Measurement::Drive {
                statusword,
                velocity_si: f64::from(velocity_actual) * scaling.drive_velocity_per_unit,
            },
            _ => return None,
        };
        self.s.control.measure(m)
    }

    /// Configure the rebooted drive again from its first setting; its NMT start once done.
    fn reconfigure<F: embedded_can::Frame + Clone>(
        &mut self,
        t: Duration,
        shared: &mut Shared<F>,
        out: &mut Out<F>,
    ) -> Option<StopCause> {
        self.reconfiguring = true;
        let ended = self
            .s
            .drive_configuration
            .start(t, &mut shared.sdo, &mut out.frames);
        self.configured(t, ended, out)
    }

    /// A transfer finished at `t`: the drive's configuration goes on, or the run stops when it
    /// failed.
    pub(super) fn on_done<F: embedded_can::Frame + Clone>(
        &mut self,
        t: Duration,
        done: &Done,
        shared: &mut Shared<F>,
        out: &mut Out<F>,
    ) {
        if let Some(cause) = self.reconfigured(t, done, shared, out) {
            self.stop_for(cause, "safe stop", out);
        }
    }

    /// A transfer finished while the drive is being configured again.
    fn reconfigured<F: embedded_can::Frame + Clone>(
        &mut self,
        t: Duration,
        done: &Done,
        shared: &mut Shared<F>,
        out: &mut Out<F>,
    ) -> Option<StopCause> {
        if !self.reconfiguring {
            return None;
        }
        let ended = self
            .s
            .drive_configuration
            .on_done(t, done, &mut shared.sdo, &mut out.frames);
        self.configured(t, ended, out)
    }

    /// The end of the drive's configuration, if it ended: start and enable it, or stop.
    fn configured<F: embedded_can::Frame + Clone>(
        &mut self,
        t: Duration,
        ended: Option<Result<Tally, ConfigureError>>,
        out: &mut Out<F>,
    ) -> Option<StopCause> {
        let drive = self.s.ids.drive;
        match ended? {
            Ok(_) => {
                self.reconfiguring = false;
                out.send(start(drive));
                self.enable_deadline = t + Duration::from_millis(self.s.enable_timeout_ms.into());
                out.log(
                    Level::INFO,
                    format!("node {}: drive configured again: enabling", drive.get()),
                );
                None
            }
            Err(error) => {
                self.reconfiguring = false;
                out.log(
                    Level::WARN,
                    format!(
                        "node {}: the rebooted drive could not be configured: {error}",
                        drive.get()
                    ),
                );
                Some(StopCause::NodeRebooted { node: drive.get() })
            }
        }
    }

    /// The timers at `t` (our heartbeat is already done): SDO retries, the compute deadline,
    /// and at the SYNC slot supervision, the stop's end and the SYNC. The report when the run
    /// ends.
    pub(super) fn tick<F: embedded_can::Frame + Clone>(
        &mut self,
        t: Duration,
        mut compute_now: bool,
        shared: &mut Shared<F>,
        out: &mut Out<F>,
    ) -> Option<Report> {
        let mut done = Vec::new();
        shared.sdo.poll(t, &mut out.frames, &mut done);
        for d in done {
            self.on_done(t, &d, shared, out);
        }
        // The compute deadline passed without both encoders: compute with what there is.
        if !compute_now && self.compute_deadline.is_some_and(|d| t >= d) {
            self.compute_deadline = None;
            self.late_cycles += 1;
            compute_now = true;
        }
        if compute_now {
            self.compute(t, shared, out);
        }
        if t < self.next_sync {
            return None;
        }
        // Supervision that is not about this cycle's data, once per cycle before the SYNC.
        let control = &self.s.control;
        if !self.stop.is_stopping() {
            if let Some(node) = shared.table.first_silent(t, self.s.heartbeat_timeout) {
                self.stop_for(
                    StopCause::HeartbeatLost { node: node.get() },
                    "safe stop",
                    out,
                );
            } else if control.phase() == Phase::Enabling && t > self.enable_deadline {
                // A drive that is ready waits for a sensor that never reported: name that one.
                let ready = control.drive_state()
                    == Some(crate::control::enable::ready_state(self.s.dry_run));
                let cause = match control.unseen_source().filter(|_| ready) {
                    Some(node) => StopCause::StaleEncoder {
                        node,
                        cycles: self.cycles.min(u64::from(u32::MAX)) as u32,
                    },
                    None => StopCause::EnableTimeout {
                        node: self.s.ids.drive.get(),
                        timeout_ms: self.s.enable_timeout_ms,
                        state: control.drive_state(),
                    },
                };
                self.stop_for(cause, "safe stop", out);
            } else if let (Some(d), Some(t0)) = (self.s.duration, control.balancing_since()) {
                if t.saturating_sub(t0) >= d {
                    self.stop.request(StopCause::Requested);
                }
            }
        }
        let control = &self.s.control;
        let at_rest = control.phase() == Phase::Stopped && control.drive_at_rest();
        if let Some(cause) = self.stop.ends(self.s.ids.drive, at_rest) {
            return Some(self.report(cause, shared, out));
        }
        self.sync_counter = if self.sync_counter >= 240 {
            1
        } else {
            self.sync_counter + 1
        };
        out.send(
            SyncRepr {
                counter: Some(self.sync_counter),
            }
            .to_frame_on(self.s.sync_cob_id),
        );
        self.sync_sent_at = t;
        self.cycles += 1;
        if self.s.control.on_sync(t) {
            out.log(
                Level::INFO,
                "drive in operation enabled: balancing".to_owned(),
            );
        }
        if self.boot_time.is_none() {
            self.boot_time = self.s.control.balancing_since();
        }
        self.compute_deadline = Some(self.next_sync + self.s.period / 2);
        // The absolute grid: a late SYNC does not shift the following ones.
        self.next_sync += self.s.period;
        while self.next_sync <= t {
            self.next_sync += self.s.period;
        }
        None
    }

    /// Compute this cycle's command at `t` and send it.
    fn compute<F: embedded_can::Frame + Clone>(
        &mut self,
        t: Duration,
        shared: &Shared<F>,
        out: &mut Out<F>,
    ) {
        let latency = t.saturating_sub(self.sync_sent_at);
        let stopping = self.stop.is_stopping();
        let c = self.s.control.compute(stopping, latency, self.sync_counter);
        let time_s = c.row.time_s;
        self.mpc.add(c.row.mpc);
        match c.switched {
            Some(Phase::Balancing) => {
                out.log(
                    Level::INFO,
                    format!("t = {time_s:.3} s: near upright: balancing"),
                );
            }
            Some(Phase::SwingUp) => out.log(
                Level::INFO,
                format!("t = {time_s:.3} s: fell out of the balancing range: swinging up"),
            ),
            _ => {}
        }
        if let Some(cause) = c.cause {
            self.stop_for(cause, "safe stop", out);
        }
        let Command {
            mut controlword,
            mut target_si,
        } = c.command;
        if self.s.dry_run && controlword.command() == cia402::Command::EnableOperation {
            out.log(
                Level::DEBUG,
                format!("dry run: would enable operation and command {target_si}"),
            );
            controlword = Controlword::switch_on();
            target_si = 0.0;
        }
        let target = self.s.control.plan().target_to_wire(target_si);
        match shared.cat.encode::<F>(&Message::DriveCommand {
            controlword,
            target,
        }) {
            Ok(frame) => out.send(frame),
            // A catalogue without the command objects is refused by its validation at load time.
            Err(e) => {
                let reason = format!("the catalogue cannot encode the drive command: {e:?}");
                self.stop_for(StopCause::BusFailure { reason }, "command not sent", out);
            }
        }
        // The row after the command: handing it to the writer thread wakes that thread, which
        // is no business of the command's way to the bus.
        out.push(super::Action::Record(c.row));
    }
}

/// NMT start of `node`.
fn start<F: embedded_can::Frame>(node: NodeId) -> F {
    NmtRepr {
        command: NmtCommand::Start,
        target: Some(node),
    }
    .to_frame()
}
