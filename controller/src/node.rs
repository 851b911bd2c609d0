//! The controller node: the shell that runs the sans-I/O [`Master`] on a [`Bus`].
//!
//! It owns the I/O and the clock and nothing else: it waits for a received frame, for the
//! master's next deadline or for the shutdown request, reads tokio time once, hands the event to
//! the master and performs the actions that come back — sends frames, records rows, logs — until
//! the master ends the run. Every decision is the master's; this is the only part of the
//! controller that reads tokio time.

use std::future::Future;
use std::pin::pin;
use std::time::Duration;

use bus::gated::Gated;
use bus::{Bus, Frame};
use tokio::time::{Instant, sleep_until};
use tracing::{Level, debug, error, info, trace, warn};

use crate::master::{Action, Master, filters};
pub use crate::master::{MasterError, Report, RunOptions};
use crate::plan::Plan;
use crate::telemetry::Recorder;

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
    let bus_error = |bus: &B, source| MasterError::Bus {
        iface: bus.name().to_string(),
        source,
    };
    bus.set_filters(&filters(&config.catalogue))
        .map_err(|e| bus_error(&bus, e))?;
    let mut master = Master::<Frame>::new(config, plan, options, bus.name());
    let since_start = || Instant::now().saturating_duration_since(started);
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
        let mut actions = tokio::select! {
            biased;
            () = &mut shutdown, if !requested && master.is_running() => {
                requested = true;
                info!("stop requested");
                master.request_stop(since_start())
            }
            r = bus.recv() => match r {
                Ok(r) => master.handle(since_start(), &r.frame),
                Err(e) => master.recv_failed(since_start(), e),
            },
            () = &mut timer, if deadline.is_some() => master.poll(since_start()),
        };
        loop {
            let mut failed = None;
            for action in actions {
                match action {
                    Action::Send(frame) => {
                        if let Err(e) = bus.send(&frame).await {
                            failed.get_or_insert(e);
                        }
                    }
                    Action::Record(row) => recorder.record(row),
                    Action::Log(level, line) => log(level, &line),
                    Action::End(result) => return result,
                }
            }
            match failed {
                // The first failure counts: the stop it causes is the master's.
                Some(e) => actions = master.send_failed(since_start(), e),
                None => break,
            }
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
