//! The controller node: the shell that runs the sans-I/O [`Master`] on a [`Bus`].
//!
//! It owns the I/O and the clock and nothing else: it waits for a received frame, for the
//! master's next deadline or for the shutdown request, reads tokio time once, hands the event to
//! the master and performs the actions that come back — sends frames, records rows, logs — until
//! the master ends the run. Every decision is the master's; this is the only part of the
//! controller that reads tokio time. After a stall (a frame that waited longer than
//! [`STALL`]) it hands over every frame that is ready before the master's timers run.
//!
//! With a predictive law it also times, on the wall clock, each call of the master that
//! computed a cycle with the law (the law and the rest of that call: what the cycle's
//! deadline sees), and puts the times into the report's MPC counts. For every cycle computed
//! on a frame it times, on the bus's clock, the reaction: from the frame's receive timestamp
//! to the shell holding it, to the master's return, to the command sent ([`Report::reaction`]).

use std::future::Future;
use std::pin::pin;
use std::time::Duration;

use bus::gated::Gated;
use bus::{Bus, Frame};
use tokio::time::{Instant, sleep_until};
use tracing::{Level, debug, error, info, trace, warn};

use crate::control::law::MpcMark;
use crate::master::{Action, Master, filters};
pub use crate::master::{MasterError, Report, RunOptions};
use crate::plan::Plan;
use crate::telemetry::{ComputeTally, ReactionTally, Recorder};

/// Boot the rig on `bus` and run the loop until a stop; `shutdown` requests a clean stop.
///
/// # Errors
/// Boot failures (a node that does not answer, fails a check or refuses its configuration)
/// and bus failures before the loop runs. Once the loop runs, every ending is a [`Report`]
/// with its stop cause.
pub async fn run<B: Bus>(
    mut bus: B,
    config: &rig::Config,
    plan: Plan,
    options: RunOptions,
    recorder: &mut Recorder,
    shutdown: impl Future<Output = ()>,
) -> Result<Report, MasterError> {
    let started = Instant::now();
    // Budget: half the sample period.
    let budget_us = (config.timing.sample_period_s * 0.5e6).round() as u64;
    let mut shell = Shell {
        recorder,
        started,
        compute: plan
            .predictive
            .is_some()
            .then(|| ComputeTally::new(budget_us)),
        reaction: ReactionTally::default(),
    };
    let bus_error = |bus: &B, source| MasterError::Bus {
        iface: bus.name().to_string(),
        source,
    };
    bus.set_filters(&filters(
        &config.catalogue,
        config.controller.position_source,
    ))
    .map_err(|e| bus_error(&bus, e))?;
    let mut master = Master::<Frame>::new(config, plan, options, bus.name());
    // Polled on every turn of the loop; behind the gate only after it woke the task.
    let shutdown = pin!(shutdown);
    let mut shutdown = Gated::new(shutdown);
    let mut requested = false;
    let mut deadline = master.next_deadline();
    let mut timer = pin!(sleep_until(started + deadline.unwrap_or(Duration::ZERO)));
    loop {
        let wanted = master.next_deadline();
        if wanted != deadline {
            // A fresh timer rather than a moved one: tokio moves a timer to a later instant
            // lazily, which would leave the runtime a wake-up at the old instant.
            timer.set(sleep_until(started + wanted.unwrap_or(Duration::ZERO)));
            deadline = wanted;
        }
        let event = tokio::select! {
            biased;
            () = &mut shutdown, if !requested && master.is_running() => Event::Shutdown,
            r = bus.recv() => match r {
                Ok(r) => Event::Frame(r),
                Err(e) => Event::RecvFailed(e),
            },
            () = &mut timer, if deadline.is_some() => Event::Timer,
        };
        if matches!(event, Event::Shutdown) {
            requested = true;
            info!("stop requested");
        }
        // After a stall (a late start, a busy host) the frames that arrived meanwhile all go to
        // the master before its timers act on the time that passed: else a boot's "node
        // absent" could reset a node whose heartbeat waits unread behind another's. (The
        // select prefers frames, and tokio sees a past-due timer and a readable socket in the
        // same turn of its driver, so a stall ends with a frame.)
        let end = match event {
            Event::Frame(r) if bus.now().saturating_since(r.timestamp) > STALL => {
                catch_up(&mut bus, &mut master, &mut shell, r).await
            }
            event => step(&mut bus, &mut master, &mut shell, event).await,
        };
        if let Some(result) = end {
            return result;
        }
    }
}

/// How long a frame may have waited before the shell counts itself stalled: beyond tokio's
/// 1 ms timer resolution, so that in virtual time, where frames are read as they arrive, every
/// frame is handled as it comes.
const STALL: Duration = Duration::from_millis(2);

/// What the shell keeps across events: where rows go, the start, the law's compute times.
struct Shell<'a> {
    recorder: &'a mut Recorder,
    started: Instant,
    /// The wall-clock time of the cycles that ran a predictive law (None: the law is the LQR).
    compute: Option<ComputeTally>,
    /// The reaction to each frame that completed a cycle.
    reaction: ReactionTally,
}

/// What woke the shell, or what it hands the master.
enum Event {
    Shutdown,
    Frame(bus::Received),
    /// A frame to hand over without running the timers ([`Master::receive`]).
    FrameOnly(bus::Received),
    RecvFailed(bus::Error),
    Timer,
}

/// After a stall: `first`, then every frame that is ready, without the timers; then the timers
/// once.
async fn catch_up<B: Bus>(
    bus: &mut B,
    master: &mut Master<Frame>,
    shell: &mut Shell<'_>,
    first: bus::Received,
) -> Option<Result<Report, MasterError>> {
    let mut next = Some(Ok(first));
    while let Some(r) = next {
        let event = match r {
            Ok(r) => Event::FrameOnly(r),
            Err(e) => Event::RecvFailed(e),
        };
        if let Some(end) = step(bus, master, shell, event).await {
            return Some(end);
        }
        next = bus.recv_if_ready().await;
    }
    step(bus, master, shell, Event::Timer).await
}

/// Hand `event` to the master and perform what it answers; the run's result once the master
/// ends it.
async fn step<B: Bus>(
    bus: &mut B,
    master: &mut Master<Frame>,
    shell: &mut Shell<'_>,
    event: Event,
) -> Option<Result<Report, MasterError>> {
    let started = shell.started;
    let since_start = || Instant::now().saturating_duration_since(started);
    // The wall clock (not tokio's, which stands still in virtual time) around the master's call.
    let began = shell.compute.is_some().then(std::time::Instant::now);
    // A frame's receive timestamp, and when the shell held it, on the bus's clock.
    let received = match &event {
        Event::Frame(r) => Some((r.timestamp, bus.now())),
        _ => None,
    };
    let mut actions = match event {
        Event::Shutdown => master.request_stop(since_start()),
        Event::Frame(r) => master.handle(since_start(), &r.frame),
        Event::FrameOnly(r) => master.receive(since_start(), &r.frame),
        Event::RecvFailed(e) => master.recv_failed(since_start(), e),
        Event::Timer => master.poll(since_start()),
    };
    let computed = received.map(|_| bus.now());
    // A cycle computed on this frame: its row is among the actions, its command the first send.
    let cycle = received.is_some()
        && actions
            .as_slice()
            .iter()
            .any(|a| matches!(a, Action::Record(_)));
    let mut sent = None;
    if let (Some(began), Some(tally)) = (began, shell.compute.as_mut()) {
        let elapsed_us = began.elapsed().as_micros().min(u128::from(u64::MAX)) as u64;
        let ran_law = actions.as_slice().iter().any(
            |a| matches!(a, Action::Record(row) if row.mpc.is_some_and(|m| m != MpcMark::Idle)),
        );
        if ran_law {
            tally.add(elapsed_us);
        }
    }
    loop {
        let mut failed = None;
        for action in actions {
            match action {
                Action::Send(frame) => match bus.send(&frame).await {
                    Ok(()) => {
                        if cycle && sent.is_none() {
                            sent = Some(bus.now());
                        }
                    }
                    Err(e) => {
                        failed.get_or_insert(e);
                    }
                },
                Action::Record(row) => shell.recorder.record(row),
                Action::Log(level, line) => log(level, &line),
                Action::End(mut result) => {
                    if let Ok(report) = &mut result {
                        if let (Some(counts), Some(tally)) = (report.mpc.as_mut(), &shell.compute) {
                            counts.compute = tally.times();
                        }
                        report.reaction = shell.reaction.times().map(Box::new);
                    }
                    return Some(result);
                }
            }
        }
        if let (Some((rx, held)), Some(computed), Some(sent)) = (received, computed, sent.take()) {
            shell.reaction.add(rx, held, computed, sent);
        }
        match failed {
            // The first failure counts: the stop it causes is the master's.
            Some(e) => actions = master.send_failed(since_start(), e),
            None => return None,
        }
    }
}

/// Log one line of the master at its level.
fn log(level: Level, line: &str) {
    match level {
        Level::ERROR => error!("{line}"),
        Level::WARN => warn!("{line}"),
        Level::INFO => info!("{line}"),
        Level::DEBUG => debug!("{line}"),
        _ => trace!("{line}"),
    }
}

#[cfg(test)]
mod tests {
    use std::sync::{Arc, Mutex};
    use std::time::SystemTime;

    use bus::{Error, Filter, Received, Timestamp};

    use super::*;

    /// A bus on the wall clock whose frames arrive while the program stalls in its first
    /// filter setup (a host that does not run it for a while after it started); everything
    /// it is asked to send is kept.
    struct Stalling {
        queued: std::collections::VecDeque<Frame>,
        arrived: Timestamp,
        sent: Arc<Mutex<Vec<Frame>>>,
        stall: Duration,
    }

    impl Bus for Stalling {
        async fn send(&mut self, frame: &Frame) -> Result<(), Error> {
            self.sent.lock().unwrap().push(*frame);
            Ok(())
        }

        async fn recv(&mut self) -> Result<Received, Error> {
            match self.queued.pop_front() {
                Some(frame) => Ok(Received {
                    frame,
                    timestamp: self.arrived,
                }),
                None => std::future::pending().await,
            }
        }

        fn set_filters(&mut self, _: &[Filter]) -> Result<(), Error> {
            std::thread::sleep(self.stall / 2);
            self.arrived = self.now();
            std::thread::sleep(self.stall / 2);
            Ok(())
        }

        fn name(&self) -> &str {
            "stalling0"
        }

        fn now(&self) -> Timestamp {
            Timestamp::from_system_time(SystemTime::now())
        }
    }

    /// The master's frames when every node's heartbeat arrives while the program stalls for
    /// `stall` after its start.
    fn sent_after_a_stall(stall: Duration) -> Vec<Frame> {
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        runtime.block_on(async {
            let config = rig::Config::default();
            let nodes = config.catalogue.nodes;
            let queued = [nodes.drive, nodes.cart_encoder, nodes.pendulum_encoder]
                .map(|node| {
                    let heartbeat = protocol::heartbeat::HeartbeatRepr {
                        node,
                        state: protocol::heartbeat::NmtState::PreOperational,
                    };
                    heartbeat.to_frame()
                })
                .into();
            let sent = Arc::new(Mutex::new(Vec::new()));
            let bus = Stalling {
                queued,
                arrived: Timestamp::new(Duration::ZERO),
                sent: Arc::clone(&sent),
                stall,
            };
            let plan = crate::plan::plan(&config).unwrap();
            let mut recorder = Recorder::None;
            let shutdown = tokio::time::sleep(stall + Duration::from_millis(20));
            let _ = run(
                bus,
                &config,
                plan,
                RunOptions::default(),
                &mut recorder,
                shutdown,
            )
            .await;
            sent.lock().unwrap().clone()
        })
    }

    /// The stall: past the boot's first reset of a silent node (two heartbeat periods).
    fn stall() -> Duration {
        3 * Duration::from_millis(rig::Config::default().timing.heartbeat_period_ms.into())
    }

    /// Assert that the master reset no node and went on with the boot (an SDO request to a node).
    fn assert_booting(sent: &[Frame]) {
        let resets = sent
            .iter()
            .filter(|f| f.raw_id() == 0 && f.data().first() == Some(&0x82));
        assert_eq!(resets.count(), 0, "sent {sent:?}");
        assert!(
            sent.iter().any(|f| (0x601..0x680).contains(&f.raw_id())),
            "sent {sent:?}"
        );
    }

    #[test]
    fn frames_that_waited_through_a_stall_go_to_the_master_before_its_timers() {
        assert_booting(&sent_after_a_stall(stall()));
    }
}
