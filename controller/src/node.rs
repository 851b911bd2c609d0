//! The controller node: boot the rig, then run the control loop until a stop.
//!
//! This is the only part of the controller that reads tokio time. Everything it decides with
//! is pure: the estimator, the law and the supervisor in [`crate::control`], the CiA 402 master
//! transitions in `protocol::cia402`, the frame classification of the catalogue.
//!
//! One cycle: send SYNC on the absolute grid `t0 + k·Ts` (a late SYNC goes out late, the next
//! one is on time again); collect this cycle's encoder TPDOs (and the drive's); as soon as both
//! encoders have answered — or at the compute deadline, half a period after the SYNC — estimate,
//! run the law and send the drive's RPDO (controlword + target); then the supervisor decides.
//! Heartbeats go out on their own period; every node's heartbeat is watched.

use std::future::Future;
use std::pin::{Pin, pin};
use std::time::Duration;

use bus::gated::Gated;
use bus::{Bus, Frame, Received};
use nalgebra::DVector;
use protocol::NodeId;
use protocol::catalogue::{Catalogue, Message};
use protocol::cia402::{self, Controlword, State};
use protocol::heartbeat::{HeartbeatRepr, NmtState};
use protocol::nmt::{NmtCommand, NmtRepr};
use protocol::od;
use protocol::sdo::SdoData;
use protocol::sync::SyncRepr;
use tokio::time::{Instant, Sleep, sleep_until};
use tracing::{debug, info, warn};

use crate::control::estimator::{Estimator, FiniteDifference};
use crate::control::law::Law;
use crate::control::reference::Reference;
use crate::control::supervisor::{self, Limits, Observation, StopCause};
use crate::control::swing_up::SwingUp;
use crate::master::{Heartbeat, MasterError, NodeEvent, NodeTable, RxCounters, SdoClient};
use crate::plan::Plan;
use crate::telemetry::{Phase, Recorder, Row};

/// How a run is to be conducted.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Stop (as requested) after this much loop time since balancing started.
    pub duration: Option<Duration>,
    /// Do everything except enabling the drive; log the commands that would be sent.
    pub dry_run: bool,
}

/// What a run ended with.
#[derive(Debug, Clone)]
pub struct Report {
    /// Why the loop stopped.
    pub stop: StopCause,
    /// Control cycles run (SYNCs sent).
    pub cycles: u64,
    /// Cycles in which the command was computed at the deadline without both encoders.
    pub late_cycles: u64,
    /// Receive counters.
    pub rx: RxCounters,
    /// Time from the start of the run to the drive reaching operation enabled.
    pub boot_time: Option<Duration>,
    /// When balancing (or swing-up) started: loop time 0 of the telemetry.
    pub balancing_started: Option<Instant>,
}

/// Node IDs the controller works with.
#[derive(Debug, Clone, Copy)]
struct Ids {
    controller: NodeId,
    drive: NodeId,
    cart: NodeId,
    pendulum: NodeId,
}

/// Boot the rig on `bus` and run the loop until a stop; `shutdown` requests a clean stop.
///
/// # Errors
/// Boot failures (a node that does not answer, an SDO abort) and bus failures before the loop
/// runs. Once the loop runs, every ending is a [`Report`] with its [`StopCause`].
pub async fn run<B: Bus>(
    mut bus: B,
    config: &rig::Config,
    plan: Plan,
    options: RunOptions,
    recorder: &mut Recorder,
    shutdown: impl Future<Output = ()>,
) -> Result<Report, MasterError> {
    let cat = &config.catalogue;
    let ids = Ids {
        controller: cat.nodes.master,
        drive: cat.nodes.drive,
        cart: cat.nodes.cart_encoder,
        pendulum: cat.nodes.pendulum_encoder,
    };
    let started = Instant::now();
    let iface = bus.name().to_string();
    bus.set_filters(&filters(cat))
        .map_err(|source| MasterError::Bus {
            iface: iface.clone(),
            source,
        })?;
    // Polled on every turn of the loop; behind the gate only after it woke the task.
    let shutdown = pin!(shutdown);
    let mut shutdown = Gated::new(shutdown);
    let mut table = NodeTable::new(&[ids.drive, ids.cart, ids.pendulum]);
    let mut rx = RxCounters::default();
    let mut backlog: Vec<Received> = Vec::new();
    let heartbeat_period = Duration::from_millis(config.timing.heartbeat_period_ms.into());
    let heartbeat_timeout = Duration::from_millis(config.timing.heartbeat_timeout_ms.into());
    let bus_err = |source| MasterError::Bus {
        iface: iface.clone(),
        source,
    };

    // 1. Wait for every node's boot-up or heartbeat; a node that stays silent gets an NMT reset
    //    communication (it then sends its boot-up again).
    let boot_deadline = started + Duration::from_millis(config.timing.boot_timeout_ms.into());
    let mut next_reset = started + 2 * heartbeat_period;
    while !table.all_seen() {
        let wake = boot_deadline.min(next_reset);
        tokio::select! {
            r = bus.recv() => {
                let r = r.map_err(&bus_err)?;
                classify_and_observe(cat, &mut table, &mut rx, &r);
            }
            () = sleep_until(wake) => {
                let now = Instant::now();
                if now >= boot_deadline {
                    let node = table.first_unseen().map_or(0, NodeId::get);
                    return Err(MasterError::NoBoot { node, timeout_ms: config.timing.boot_timeout_ms });
                }
                if let Some(node) = table.first_unseen() {
                    debug!(node = node.get(), "no boot-up yet: NMT reset communication");
                    let nmt = NmtRepr { command: NmtCommand::ResetCommunication, target: Some(node) };
                    bus.send(&nmt.to_frame()).await.map_err(&bus_err)?;
                }
                next_reset = now + 2 * heartbeat_period;
            }
        }
    }
    info!(
        elapsed_ms = started.elapsed().as_millis() as u64,
        "all nodes present"
    );

    // Our own heartbeat first, so that the drive's consumer starts watching us.
    let own_heartbeat = HeartbeatRepr {
        node: ids.controller,
        state: NmtState::Operational,
    };
    bus.send(&own_heartbeat.to_frame())
        .await
        .map_err(&bus_err)?;
    let mut next_heartbeat = Instant::now() + heartbeat_period;

    // 2. Configure the nodes over SDO, our heartbeat going on meanwhile. The drive's heartbeat
    //    consumer is written last, just before the loop that keeps the heartbeat going.
    {
        let own = Heartbeat {
            frame: own_heartbeat.to_frame(),
            period: heartbeat_period,
            next: next_heartbeat,
        };
        let mut sdo = sdo_client(&mut bus, config, &mut backlog, own);
        let hb_ms = config.timing.heartbeat_period_ms;
        for (node, preset) in [
            (ids.cart, plan.preset_counts[0]),
            (ids.pendulum, plan.preset_counts[1]),
        ] {
            sdo.download(
                node,
                od::PRODUCER_HEARTBEAT_TIME.sub(0),
                SdoData::u16(hb_ms),
            )
            .await?;
            sdo.download(node, od::PRESET_VALUE.sub(0), SdoData::i32(preset))
                .await?;
        }
        configure_drive(&mut sdo, config, &plan, ids).await?;
        if let Some(h) = sdo.heartbeat {
            next_heartbeat = h.next;
        }
    }
    for r in std::mem::take(&mut backlog) {
        classify_and_observe(cat, &mut table, &mut rx, &r);
    }

    // 3. NMT start, then the cyclic phase (enable sequence, balancing, stop).
    for node in [ids.cart, ids.pendulum, ids.drive] {
        let nmt = NmtRepr {
            command: NmtCommand::Start,
            target: Some(node),
        };
        bus.send(&nmt.to_frame()).await.map_err(&bus_err)?;
    }

    let period = Duration::from_secs_f64(config.timing.sample_period_s);
    let mut cycle = Cycle::new(&plan, config);
    cycle.dry_run = options.dry_run;
    let mut next_sync = Instant::now() + period;
    let mut sync_counter: u8 = 0;
    let mut cycles: u64 = 0;
    let mut late_cycles: u64 = 0;
    let mut stop: Option<StopCause> = None;
    let mut stop_cycles: u32 = 0;
    let mut enable_deadline =
        Instant::now() + Duration::from_millis(config.timing.boot_timeout_ms.into());
    let reference = Reference::from_scenario(&config.scenario);
    let limits = Limits {
        stale_cycles: config.controller.stale_cycles,
        angle_limit_deg: config.controller.angle_limit_deg,
        soft_limit: config.controller.soft_limit,
    };
    let compute_offset = period / 2;
    let mut sync_sent_at = Instant::now();
    // How many cycles the drive gets to come to rest after a stop before the master gives up.
    let linger_cycles = (0.5 / config.timing.sample_period_s).ceil() as u32;

    let mut timer = pin!(sleep_until(next_sync));
    // This cycle's compute deadline, on a timer of its own, dropped once both encoders are in
    // (`None` outside that wait): moving one timer from the deadline back out to the next SYNC
    // would leave the runtime a wake-up at the deadline anyway (tokio moves a timer to a later
    // instant lazily).
    let mut compute_timer: Pin<&mut Option<Sleep>> = pin!(None);
    let report = |stop: StopCause, cycles, late_cycles, rx, cycle: &Cycle| Report {
        stop,
        cycles,
        late_cycles,
        rx,
        boot_time: cycle.boot_time,
        balancing_started: cycle.balancing_since,
    };
    // A failed send is a bus failure: stop safely, and end once the bus is gone for good.
    macro_rules! send {
        ($frame:expr) => {
            if let Err(e) = bus.send(&$frame).await {
                if stop.is_none() {
                    warn!(error = %e, "send failed: safe stop");
                    stop = Some(StopCause::BusFailure { reason: e.to_string() });
                }
                if e.is_fatal() {
                    return Ok(report(stop.clone().unwrap(), cycles, late_cycles, rx, &cycle));
                }
            }
        };
    }
    loop {
        let wake = next_sync.min(next_heartbeat);
        if timer.deadline() != wake {
            timer.as_mut().reset(wake);
        }
        let mut compute_now = false;
        tokio::select! {
            biased;
            () = &mut shutdown, if stop.is_none() => {
                info!("stop requested");
                stop = Some(StopCause::Requested);
            }
            r = bus.recv() => match r {
                Ok(r) => {
                    if let Some(cause) = cycle.on_frame(cat, &mut table, &mut rx, &r) {
                        if stop.is_none() {
                            warn!(%cause, "safe stop");
                            stop = Some(cause);
                        }
                    }
                    if let Some(node) = cycle.restart.take() {
                        debug!(node = node.get(), "node still pre-operational: NMT start again");
                        send!(NmtRepr { command: NmtCommand::Start, target: Some(node) }.to_frame::<Frame>());
                    }
                    if let Some(node) = cycle.rebooted.take().filter(|_| stop.is_none()) {
                        warn!(node = node.get(), "drive rebooted: configuring and enabling it again (controller.re_enable)");
                        let configured = {
                            let own = Heartbeat { frame: own_heartbeat.to_frame(), period: heartbeat_period, next: next_heartbeat };
                            let mut sdo = sdo_client(&mut bus, config, &mut backlog, own);
                            let result = configure_drive(&mut sdo, config, &plan, ids).await;
                            if let Some(h) = sdo.heartbeat {
                                next_heartbeat = h.next;
                            }
                            result
                        };
                        match configured {
                            Ok(()) => {
                                send!(NmtRepr { command: NmtCommand::Start, target: Some(node) }.to_frame::<Frame>());
                                cycle.restart_after_reboot(&plan);
                                enable_deadline = Instant::now()
                                    + Duration::from_millis(config.timing.boot_timeout_ms.into());
                                info!(node = node.get(), "drive configured again: enabling");
                            }
                            Err(error) => {
                                warn!(node = node.get(), %error, "the rebooted drive could not be configured: safe stop");
                                stop = Some(StopCause::NodeRebooted { node: node.get() });
                            }
                        }
                        // What came in meanwhile.
                        for r in std::mem::take(&mut backlog) {
                            if let Some(cause) = cycle.on_frame(cat, &mut table, &mut rx, &r) {
                                if stop.is_none() {
                                    warn!(%cause, "safe stop");
                                    stop = Some(cause);
                                }
                            }
                        }
                    }
                    if compute_timer.is_some() && cycle.both_encoders_fresh() {
                        compute_timer.set(None);
                        compute_now = true;
                    }
                }
                Err(e) => {
                    if stop.is_none() {
                        warn!(error = %e, "bus failure: safe stop");
                        stop = Some(StopCause::BusFailure { reason: e.to_string() });
                    }
                    if e.is_fatal() {
                        return Ok(report(stop.clone().unwrap(), cycles, late_cycles, rx, &cycle));
                    }
                }
            },
            () = &mut timer => {}
            () = async {
                match compute_timer.as_mut().as_pin_mut() {
                    Some(deadline) => deadline.await,
                    None => std::future::pending().await,
                }
            } => {}
        }
        // The timers are checked after whichever branch woke the loop: one that wakes late, or
        // only for frames (a flood), past a deadline still sends the heartbeat, and this
        // cycle's command before the next SYNC.
        let mut now = Instant::now();
        if now >= next_heartbeat {
            send!(own_heartbeat.to_frame::<Frame>());
            now = Instant::now();
            next_heartbeat += heartbeat_period;
            if next_heartbeat <= now {
                next_heartbeat = now + heartbeat_period;
            }
        }
        // The compute deadline passed without both encoders: compute with what there is.
        if !compute_now
            && compute_timer
                .as_ref()
                .get_ref()
                .as_ref()
                .is_some_and(|deadline| now >= deadline.deadline())
        {
            compute_timer.set(None);
            late_cycles += 1;
            compute_now = true;
        }
        if compute_now {
            let latency = now.saturating_duration_since(sync_sent_at);
            let (command, cause) = cycle.compute(
                &plan,
                &reference,
                &limits,
                latency,
                stop.is_some(),
                recorder,
                sync_counter,
            );
            if let Some(cause) = cause {
                if stop.is_none() {
                    warn!(%cause, "safe stop");
                    stop = Some(cause);
                }
            }
            send_command(&mut bus, cat, &plan, &options, command, &mut stop).await;
            now = Instant::now();
        }
        if now < next_sync {
            continue;
        }
        // Supervision that is not about this cycle's data, once per cycle before the SYNC.
        if stop.is_none() {
            if let Some(node) = table.first_silent(now, heartbeat_timeout) {
                warn!(node = node.get(), "heartbeat lost: safe stop");
                stop = Some(StopCause::HeartbeatLost { node: node.get() });
            }
        }
        if stop.is_none() && cycle.phase == Phase::Enabling && now > enable_deadline {
            return Err(MasterError::EnableTimeout {
                node: ids.drive.get(),
                timeout_ms: config.timing.boot_timeout_ms,
                state: format!("{:?}", cycle.drive_state),
            });
        }
        if stop.is_none() {
            if let (Some(d), Some(t0)) = (options.duration, cycle.balancing_since) {
                if now.saturating_duration_since(t0) >= d {
                    stop = Some(StopCause::Requested);
                }
            }
        }
        if let Some(cause) = &stop {
            stop_cycles += 1;
            let drive_gone =
                matches!(cause, StopCause::HeartbeatLost { node } if *node == ids.drive.get());
            if drive_gone
                || stop_cycles > linger_cycles
                || (cycle.phase == Phase::Stopped && cycle.drive_at_rest())
            {
                info!(%cause, cycles, "loop ended");
                return Ok(report(cause.clone(), cycles, late_cycles, rx, &cycle));
            }
        }
        sync_counter = if sync_counter >= 240 {
            1
        } else {
            sync_counter + 1
        };
        send!(
            SyncRepr {
                counter: Some(sync_counter)
            }
            .to_frame::<Frame>()
        );
        sync_sent_at = Instant::now();
        cycles += 1;
        cycle.on_sync(sync_sent_at, &plan);
        if cycle.boot_time.is_none() && cycle.balancing_since.is_some() {
            cycle.boot_time = Some(sync_sent_at.saturating_duration_since(started));
        }
        compute_timer.set(Some(sleep_until(next_sync + compute_offset)));
        // The absolute grid: a late SYNC does not shift the following ones.
        next_sync += period;
        while next_sync <= sync_sent_at {
            next_sync += period;
        }
    }
}

/// The SDO client of the configuration phases, keeping our heartbeat `own` going.
fn sdo_client<'a, B: Bus>(
    bus: &'a mut B,
    config: &'a rig::Config,
    backlog: &'a mut Vec<Received>,
    own: Heartbeat,
) -> SdoClient<'a, B> {
    SdoClient {
        bus,
        catalogue: &config.catalogue,
        timeout: Duration::from_millis(config.timing.sdo_timeout_ms.into()),
        backlog,
        heartbeat: Some(own),
    }
}

/// Configure the drive over SDO: heartbeat producer, mode of operation, RPDO deadline, target
/// 0, and last our heartbeat in its consumer (from then on it watches us). At boot, and again
/// for a drive that rebooted when `controller.re_enable` allows it.
async fn configure_drive<B: Bus>(
    sdo: &mut SdoClient<'_, B>,
    config: &rig::Config,
    plan: &Plan,
    ids: Ids,
) -> Result<(), MasterError> {
    let drive = ids.drive;
    let consumer =
        (u32::from(ids.controller.get()) << 16) | u32::from(config.timing.heartbeat_timeout_ms);
    sdo.download(
        drive,
        od::PRODUCER_HEARTBEAT_TIME.sub(0),
        SdoData::u16(config.timing.heartbeat_period_ms),
    )
    .await?;
    sdo.download(
        drive,
        od::MODES_OF_OPERATION.sub(0),
        SdoData::i8(i8::from(plan.mode)),
    )
    .await?;
    sdo.download(
        drive,
        od::RPDO1_COMMUNICATION.sub(5),
        SdoData::u16(config.timing.rpdo_timeout_ms() as u16),
    )
    .await?;
    sdo.download(drive, plan.target_object.sub(0), SdoData::i32(0))
        .await?;
    sdo.download(
        drive,
        od::CONSUMER_HEARTBEAT_TIME.sub(1),
        SdoData::u32(consumer),
    )
    .await
}

/// Kernel receive filters for exactly what the controller consumes: the drive's and encoders'
/// TPDOs, their SDO responses, heartbeats and emergencies.
pub fn filters(cat: &Catalogue) -> Vec<bus::Filter> {
    let n = &cat.nodes;
    let mut ids = vec![
        cat.drive_tpdo1_cob_id(),
        cat.drive_tpdo2_cob_id(),
        cat.cart_encoder_tpdo1_cob_id(),
        cat.pendulum_encoder_tpdo1_cob_id(),
    ];
    for node in [n.drive, n.cart_encoder, n.pendulum_encoder] {
        ids.extend([
            protocol::CobId::sdo_tx(node),
            protocol::CobId::heartbeat(node),
            protocol::CobId::emcy(node),
        ]);
    }
    ids.into_iter()
        .map(|c| bus::Filter::standard(c.raw()))
        .collect()
}

/// Classify a frame, count it and fold it into the node table.
fn classify_and_observe(
    cat: &Catalogue,
    table: &mut NodeTable,
    rx: &mut RxCounters,
    r: &Received,
) -> (Message, Option<NodeEvent>) {
    rx.frames += 1;
    let message = cat.classify(&r.frame);
    match message {
        Message::Unknown { .. } => rx.unknown += 1,
        Message::Malformed { .. } => rx.malformed += 1,
        _ => {}
    }
    let event = table.observe(Instant::now, &message);
    (message, event)
}

/// The command of one cycle: controlword and target in SI units.
#[derive(Debug, Clone, Copy)]
struct Command {
    controlword: Controlword,
    /// Target velocity in m/s or voltage in V.
    target_si: f64,
}

async fn send_command<B: Bus>(
    bus: &mut B,
    cat: &Catalogue,
    plan: &Plan,
    options: &RunOptions,
    command: Command,
    stop: &mut Option<StopCause>,
) {
    let mut controlword = command.controlword;
    let mut target_si = command.target_si;
    if options.dry_run && controlword.command() == cia402::Command::EnableOperation {
        debug!(
            target = command.target_si,
            "dry run: would enable operation and command"
        );
        controlword = Controlword::switch_on();
        target_si = 0.0;
    }
    let target = plan.target_to_wire(target_si);
    let sent = match cat.encode::<Frame>(&Message::DriveCommand {
        controlword,
        target,
    }) {
        Ok(frame) => bus.send(&frame).await.map_err(|e| e.to_string()),
        // A catalogue without the command objects is refused by its validation at load time.
        Err(e) => Err(format!(
            "the catalogue cannot encode the drive command: {e:?}"
        )),
    };
    if let Err(reason) = sent {
        if stop.is_none() {
            warn!(%reason, "command not sent: safe stop");
            *stop = Some(StopCause::BusFailure { reason });
        }
    }
}

/// The per-cycle state of the loop.
struct Cycle {
    phase: Phase,
    estimator: Estimator,
    law: Law,
    /// Latest positions in SI units and raw counts, and when each was last fresh.
    measured: [f64; 2],
    counts: [i64; 2],
    fresh: [bool; 2],
    age: [u32; 2],
    seen: [bool; 2],
    drive_state: Option<State>,
    drive_velocity: f64,
    previous_controlword: Controlword,
    balancing_since: Option<Instant>,
    sync_at: Instant,
    /// The last two commands computed, newest first.
    commands: [f64; 2],
    /// Workspace of `compute`: this cycle's state estimate and reference state.
    x: DVector<f64>,
    reference_state: DVector<f64>,
    encoder_nodes: [u8; 2],
    /// The position comes from the drive's position actual (TPDO2), not the cart encoder.
    position_from_drive: bool,
    /// A node to send NMT start again.
    restart: Option<NodeId>,
    /// The drive, and whether one that reboots is configured and enabled again.
    drive: NodeId,
    re_enable: bool,
    /// The drive rebooted and is to be configured and enabled again.
    rebooted: Option<NodeId>,
    /// Finite differences, run alongside: the estimate while swinging up.
    fallback: FiniteDifference,
    /// The swing-up controller, when the run starts hanging down.
    swing: Option<SwingUp>,
    /// Time from the start of the run to the drive in operation enabled.
    boot_time: Option<Duration>,
    /// Never enable the drive.
    dry_run: bool,
}

/// The SI position an encoder count stands for: the middle of its count interval.
///
/// An encoder reports `k` for every position in `[k, k + 1)` counts (it floors), so `k` itself
/// is biased by half a count; near an unstable equilibrium that bias is not harmless — the
/// estimator explains a constant tilt with dynamics and the loop settles off its reference.
fn reconstruct(scaling: protocol::catalogue::EncoderScaling, counts: i32) -> f64 {
    (f64::from(counts) + 0.5) * scaling.si_per_count()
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

/// An angle in (−π, π].
fn wrap_angle(a: f64) -> f64 {
    let w = a.rem_euclid(std::f64::consts::TAU);
    if w > std::f64::consts::PI {
        w - std::f64::consts::TAU
    } else {
        w
    }
}

impl Cycle {
    fn new(plan: &Plan, config: &rig::Config) -> Self {
        let cat = &config.catalogue;
        Cycle {
            phase: Phase::Enabling,
            estimator: plan.estimator.clone(),
            law: plan.law(),
            measured: [0.0; 2],
            counts: [0; 2],
            fresh: [false; 2],
            age: [0; 2],
            seen: [false; 2],
            drive_state: None,
            drive_velocity: 0.0,
            previous_controlword: Controlword::disable_voltage(),
            balancing_since: None,
            sync_at: Instant::now(),
            commands: [0.0; 2],
            x: DVector::zeros(plan.state_names.len()),
            reference_state: DVector::zeros(plan.state_names.len()),
            encoder_nodes: [
                if config.controller.position_source == rig::PositionSource::Drive {
                    cat.nodes.drive.get()
                } else {
                    cat.nodes.cart_encoder.get()
                },
                cat.nodes.pendulum_encoder.get(),
            ],
            position_from_drive: config.controller.position_source == rig::PositionSource::Drive,
            restart: None,
            drive: cat.nodes.drive,
            re_enable: config.controller.re_enable,
            rebooted: None,
            fallback: FiniteDifference::new(
                plan.layout,
                plan.state_names.len(),
                plan.sample_period_s,
            ),
            swing: plan
                .swing_up
                .then(|| swing_up_for(config, plan.sample_period_s)),
            boot_time: None,
            dry_run: false,
        }
    }

    /// The drive rebooted and was configured again: enable it again from scratch, with the
    /// estimator and the law as at the start (the plant moved while the drive was away).
    fn restart_after_reboot(&mut self, plan: &Plan) {
        self.phase = Phase::Enabling;
        self.estimator = plan.estimator.clone();
        self.law = plan.law();
        self.drive_state = None;
        self.drive_velocity = 0.0;
        self.previous_controlword = Controlword::disable_voltage();
        self.commands = [0.0; 2];
        self.fallback =
            FiniteDifference::new(plan.layout, plan.state_names.len(), plan.sample_period_s);
    }

    fn both_encoders_fresh(&self) -> bool {
        self.fresh[0] && self.fresh[1]
    }

    fn drive_at_rest(&self) -> bool {
        self.drive_velocity.abs() < 1e-4
            && matches!(
                self.drive_state,
                Some(
                    State::SwitchOnDisabled
                        | State::ReadyToSwitchOn
                        | State::SwitchedOn
                        | State::Fault
                )
            )
    }

    fn on_sync(&mut self, now: Instant, plan: &Plan) {
        self.sync_at = now;
        self.fresh = [false; 2];
        // A dry run never enables the drive: switched on is as far as it goes, and the loop runs
        // from there with the commands logged instead of applied.
        let ready = if self.dry_run {
            State::SwitchedOn
        } else {
            State::OperationEnabled
        };
        // Balancing needs both positions: an encoder that missed its NMT start (a lost frame)
        // sends none until it is started again, and the loop must not balance blind meanwhile.
        if self.phase == Phase::Enabling
            && self.drive_state == Some(ready)
            && self.seen == [true; 2]
        {
            self.phase = if plan.swing_up {
                Phase::SwingUp
            } else {
                Phase::Balancing
            };
            // After a re-enable the reference and the telemetry keep their time.
            self.balancing_since.get_or_insert(now);
            info!("drive in operation enabled: balancing");
        }
    }

    /// Handle one received frame; a returned cause stops the loop.
    #[allow(clippy::too_many_arguments)]
    fn on_frame(
        &mut self,
        cat: &Catalogue,
        table: &mut NodeTable,
        rx: &mut RxCounters,
        r: &Received,
    ) -> Option<StopCause> {
        let (message, event) = classify_and_observe(cat, table, rx, r);
        // A node that missed its NMT start (a lost frame) reports pre-operational: start it again.
        if let Message::Heartbeat(hb) = message {
            if hb.state == NmtState::PreOperational && self.phase == Phase::Enabling {
                self.restart = Some(hb.node);
            }
        }
        match event {
            Some(NodeEvent::BootUp(node)) if node == self.drive && self.re_enable => {
                self.rebooted = Some(node);
            }
            Some(NodeEvent::BootUp(node)) if self.phase != Phase::Enabling => {
                return Some(StopCause::NodeRebooted { node: node.get() });
            }
            Some(NodeEvent::Emergency { node, code }) => {
                return Some(StopCause::Emergency {
                    node: node.get(),
                    code,
                });
            }
            _ => {}
        }
        match message {
            Message::CartEncoder { position } if !self.position_from_drive => {
                self.encoder(
                    0,
                    i64::from(position),
                    reconstruct(cat.scaling.cart_encoder, position),
                );
            }
            Message::DrivePosition { position_actual } if self.position_from_drive => {
                let si = f64::from(position_actual) * cat.scaling.drive_position_per_unit;
                self.encoder(0, i64::from(position_actual), si);
            }
            Message::PendulumEncoder { position } => {
                // Kept continuous (no jump at ±π while swinging); wrapped where it is used.
                let angle = reconstruct(cat.scaling.pendulum_encoder, position);
                let angle = if self.seen[1] {
                    self.measured[1] + wrap_angle(angle - self.measured[1])
                } else {
                    angle
                };
                self.encoder(1, i64::from(position), angle);
            }
            Message::DriveStatus {
                statusword,
                velocity_actual,
            } => {
                let state = statusword.state();
                self.drive_state = state;
                self.drive_velocity =
                    f64::from(velocity_actual) * cat.scaling.drive_velocity_per_unit;
                if state == Some(State::Fault) && self.phase != Phase::Enabling {
                    return Some(StopCause::DriveFault {
                        statusword: statusword.0,
                    });
                }
            }
            _ => {}
        }
        None
    }

    fn encoder(&mut self, i: usize, counts: i64, si: f64) {
        self.counts[i] = counts;
        self.measured[i] = si;
        self.fresh[i] = true;
        self.seen[i] = true;
        self.age[i] = 0;
    }

    /// Estimate, supervise, run the law, record the row: the command to send, and the cause
    /// when this cycle stops the loop.
    #[allow(clippy::too_many_arguments)]
    fn compute(
        &mut self,
        plan: &Plan,
        reference: &Reference,
        limits: &Limits,
        latency: Duration,
        stopping: bool,
        recorder: &mut Recorder,
        sync_counter: u8,
    ) -> (Command, Option<StopCause>) {
        for i in 0..2 {
            if !self.fresh[i] && self.seen[i] {
                self.age[i] += 1;
            }
        }
        let swinging = self.phase == Phase::SwingUp;
        let continuous = [
            plan.position_sign * self.measured[0],
            plan.angle_sign * self.measured[1],
        ];
        let y = if swinging {
            continuous
        } else {
            [continuous[0], wrap_angle(continuous[1])]
        };
        // The command that acted on the plant during the period that just ended: the previous
        // one, or the one before it when commands act one sample late (cyclic synchronous).
        let acting = if plan.delay_steps > 0 {
            self.commands[1]
        } else {
            self.commands[0]
        };
        // Far from upright the linear model means nothing: swing-up runs on finite differences,
        // and the Kalman filter takes over from their estimate when balancing starts.
        let fd = self.fallback.update(&continuous);
        if swinging {
            self.x.copy_from(fd);
        } else {
            self.x.copy_from(self.estimator.update(&y, acting));
        }
        let x = &self.x;
        let t = self.balancing_since.map_or(0.0, |t0| {
            self.sync_at.saturating_duration_since(t0).as_secs_f64()
        });
        let r = if self.phase == Phase::Enabling {
            0.0
        } else {
            reference.at(t)
        };
        self.reference_state.fill(0.0);
        self.reference_state[plan.position_index] = r;
        let reference_state = &self.reference_state;

        let mut cause = None;
        if !stopping && matches!(self.phase, Phase::Balancing | Phase::SwingUp) {
            let obs = Observation {
                encoder_age: [
                    (self.encoder_nodes[0], self.age[0]),
                    (self.encoder_nodes[1], self.age[1]),
                ],
                angle_rad: y[1],
                position: y[0],
                balancing: self.phase == Phase::Balancing,
            };
            cause = supervisor::check(limits, &obs);
        }
        let stopping = stopping || cause.is_some();

        let (u, saturated, controlword) = match self.phase {
            Phase::Enabling => {
                let target = State::OperationEnabled;
                let cw = self
                    .drive_state
                    .and_then(|s| cia402::next_command(s, target, self.previous_controlword))
                    .unwrap_or(Controlword::shutdown());
                self.law.reset();
                (0.0, false, cw)
            }
            Phase::Balancing | Phase::SwingUp if !stopping => match self.swing.as_mut() {
                Some(swing) => {
                    let mode = swing.update(x.as_slice());
                    match (self.phase, mode) {
                        (Phase::SwingUp, crate::control::swing_up::Mode::Balance) => {
                            info!(t, "near upright: balancing");
                            self.phase = Phase::Balancing;
                            self.law.reset();
                            if let Estimator::Kalman(k) = &mut self.estimator {
                                let mut fd = self.fallback.estimate().clone();
                                fd[plan.angle_index] = wrap_angle(fd[plan.angle_index]);
                                k.set_estimate(&fd);
                            }
                        }
                        (Phase::Balancing, crate::control::swing_up::Mode::SwingUp) => {
                            info!(t, "fell out of the balancing range: swinging up");
                            self.phase = Phase::SwingUp;
                        }
                        _ => {}
                    }
                    if self.phase == Phase::Balancing {
                        let mut upright = x.clone();
                        upright[plan.angle_index] = wrap_angle(upright[plan.angle_index]);
                        let out = self.law.compute(&upright, reference_state);
                        (out.u, out.saturated, Controlword::enable_operation())
                    } else {
                        let u = swing.command(x.as_slice());
                        (u, u.abs() >= plan.u_max, Controlword::enable_operation())
                    }
                }
                None => {
                    let out = self.law.compute(x, reference_state);
                    (out.u, out.saturated, Controlword::enable_operation())
                }
            },
            _ => {
                // Safe stop: command zero and quick-stop the drive.
                self.phase = Phase::Stopped;
                (0.0, false, Controlword::quick_stop())
            }
        };
        self.commands = [u, self.commands[0]];
        self.previous_controlword = controlword;
        recorder.record(Row {
            time_s: t,
            sync_counter,
            counts: self.counts,
            estimate: x.iter().copied().collect(),
            reference: r,
            u,
            saturated,
            latency_us: latency.as_micros().min(u128::from(u32::MAX)) as u32,
            phase: self.phase,
        });
        (
            Command {
                controlword,
                target_si: plan.command_sign * u * plan.command_per_u,
            },
            cause,
        )
    }
}
