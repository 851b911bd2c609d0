//! How the true plant state reaches the encoders.
//!
//! Between processes (SocketCAN) it travels on the plant link: the drive steps its physics on
//! a timer and publishes every `drive.plant_state_every`-th state, stamped with the instant it
//! was true; the encoders take what arrives and extrapolate from it ([`TruthSource::Link`]).
//! A drive that runs behind (its process stalled, then replaying the steps it missed) sends
//! the states of a sampling instant after the SYNC of that instant: an encoder about to sample
//! waits for them while [`LinkCoverage`] says they are still due, at most
//! [`crate::Node::plant_link_wait`], and then samples what it has, placed at its stamp.
//!
//! In one process (the simulated rig) the harness wires a [`SamplingHub`] between the drive
//! and the encoders: the drive steps its physics only when a call comes, and an encoder that is
//! about to sample asks the hub for the state at its sampling instant ([`PlantSampler`]). The
//! hub answers at once if the drive has already handled everything up to that instant;
//! otherwise it asks the drive ([`PlantServer`]) to handle its frames up to the instant and to
//! advance the physics to it, and waits for that. So the encoders sample exactly the state of
//! their instant whichever task the scheduler runs first. The drive still publishes every
//! state on the plant link, for the ground-truth recording.

use std::collections::VecDeque;
use std::future::poll_fn;
use std::sync::{Arc, Mutex, MutexGuard};
use std::task::{Poll, Waker};
use std::time::Duration;

use bus::Timestamp;
use protocol::plant_link::PlantState;

/// Where a node's true plant state comes from, or goes to besides the plant link.
#[derive(Debug, Default)]
pub enum TruthSource {
    /// Only the plant link carries it (separate processes).
    #[default]
    Link,
    /// The node owns the plant and answers the samplers of a hub.
    Serve(PlantServer),
    /// The node samples through a hub instead of the plant link.
    Sample(PlantSampler),
}

/// How far back the hub keeps published states, behind the drive's latest call: for a
/// sampler whose instant the drive has already passed (a frame for the drive stamped just
/// after the sampling frame, handled first). More than a simulated bus's lookahead.
pub const HISTORY: Duration = Duration::from_millis(10);

/// The meeting point of one process's plant owner and its samplers. Cheap to clone.
#[derive(Debug, Clone, Default)]
pub struct SamplingHub {
    shared: Arc<Mutex<Shared>>,
}

#[derive(Debug, Default)]
struct Shared {
    /// The attached server's number; 0 while none ever attached.
    generation: u64,
    attached: bool,
    /// Everything up to this instant is handled: the published states up to it are final.
    reached: Option<Timestamp>,
    /// Published states, oldest first, covering [`HISTORY`] behind `reached`.
    recent: VecDeque<(Timestamp, PlantState)>,
    /// The latest instant a sampler waits for.
    wanted: Option<Timestamp>,
    server: Option<Waker>,
    samplers: Vec<Waker>,
    /// Requests the server had to handle (the samplers found it behind).
    requests: u64,
}

impl Shared {
    fn wake_samplers(&mut self) {
        for waker in self.samplers.drain(..) {
            waker.wake();
        }
    }

    /// The latest published state stamped no later than `at`.
    fn latest_until(&self, at: Timestamp) -> Option<(Timestamp, PlantState)> {
        self.recent
            .iter()
            .rev()
            .find(|(stamp, _)| *stamp <= at)
            .copied()
    }
}

impl SamplingHub {
    /// A hub with no plant attached.
    pub fn new() -> SamplingHub {
        SamplingHub::default()
    }

    fn lock(&self) -> MutexGuard<'_, Shared> {
        // The state stays consistent under a panic elsewhere: never a second panic.
        self.shared
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    /// Attach a freshly powered-on plant owner, replacing any earlier one (a restarted drive).
    pub fn serve(&self) -> PlantServer {
        let mut shared = self.lock();
        shared.generation += 1;
        shared.attached = true;
        shared.reached = None;
        shared.recent.clear();
        shared.wanted = None;
        shared.wake_samplers();
        PlantServer {
            hub: self.clone(),
            generation: shared.generation,
        }
    }

    /// A sampler of whichever plant owner is attached.
    pub fn sampler(&self) -> PlantSampler {
        PlantSampler { hub: self.clone() }
    }

    /// How many times a sampler found the server behind its instant and had it catch up.
    pub fn requests(&self) -> u64 {
        self.lock().requests
    }
}

/// The plant owner's end of a [`SamplingHub`]; detaches when dropped (a killed drive).
#[derive(Debug)]
pub struct PlantServer {
    hub: SamplingHub,
    generation: u64,
}

impl PlantServer {
    /// The next instant a sampler waits for: handle the frames up to it, advance to it, then
    /// report [`PlantServer::advanced`]. Cancel-safe.
    pub async fn requested(&mut self) -> Timestamp {
        poll_fn(|cx| {
            let mut shared = self.hub.lock();
            if shared.generation == self.generation
                && let Some(at) = shared.wanted.take()
            {
                shared.requests += 1;
                return Poll::Ready(at);
            }
            if !shared
                .server
                .as_ref()
                .is_some_and(|w| w.will_wake(cx.waker()))
            {
                shared.server = Some(cx.waker().clone());
            }
            Poll::Pending
        })
        .await
    }

    /// Everything up to `at` is handled, and `published` are the states published since the
    /// last report, stamped, oldest first.
    pub fn advanced(
        &self,
        at: Timestamp,
        published: impl IntoIterator<Item = (Timestamp, PlantState)>,
    ) {
        let mut shared = self.hub.lock();
        if shared.generation != self.generation {
            return;
        }
        shared.recent.extend(published);
        let reached = shared.reached.map_or(at, |r| r.max(at));
        shared.reached = Some(reached);
        if shared.wanted.is_some_and(|wanted| wanted <= reached) {
            shared.wanted = None;
        }
        while shared.recent.len() > 1
            && shared
                .recent
                .front()
                .is_some_and(|(stamp, _)| *stamp + HISTORY < reached)
        {
            shared.recent.pop_front();
        }
        if !shared.samplers.is_empty() {
            shared.wake_samplers();
        }
    }
}

impl Drop for PlantServer {
    fn drop(&mut self) {
        let mut shared = self.hub.lock();
        if shared.generation == self.generation {
            shared.attached = false;
            shared.wanted = None;
            shared.server = None;
            shared.wake_samplers();
        }
    }
}

/// A sampler's end of a [`SamplingHub`].
#[derive(Debug, Clone)]
pub struct PlantSampler {
    hub: SamplingHub,
}

impl PlantSampler {
    /// The true state at `at`: the latest state the plant owner published up to `at` once it
    /// has handled everything up to `at`, with its stamp. `None` while no owner is attached
    /// (the drive is not running) or it has published nothing up to `at`.
    pub async fn state_at(&mut self, at: Timestamp) -> Option<(Timestamp, PlantState)> {
        poll_fn(|cx| {
            let mut shared = self.hub.lock();
            if !shared.attached {
                return Poll::Ready(None);
            }
            if shared.reached.is_some_and(|reached| reached >= at) {
                return Poll::Ready(shared.latest_until(at));
            }
            shared.wanted = Some(shared.wanted.map_or(at, |wanted| wanted.max(at)));
            if let Some(server) = shared.server.take() {
                server.wake();
            }
            if !shared.samplers.iter().any(|w| w.will_wake(cx.waker())) {
                shared.samplers.push(cx.waker().clone());
            }
            Poll::Pending
        })
        .await
    }
}

/// A publisher whose newest state is this much older than the sampling instant is not waited
/// for (a drive that stopped or vanished): the encoders hold what they have.
pub const LINK_STALE: Duration = Duration::from_millis(50);

/// Which plant states the plant link has brought, per plant-link ID: the instant of the
/// newest, and the spacing of the last two (the publisher's interval). Pure.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct LinkCoverage {
    /// (CAN ID, newest instant, interval).
    publishers: Vec<(u32, Timestamp, Option<Duration>)>,
}

impl LinkCoverage {
    /// A state of publisher `id`, true at `at`, was taken.
    pub fn took(&mut self, id: u32, at: Timestamp) {
        match self.publishers.iter_mut().find(|(i, _, _)| *i == id) {
            Some((_, newest, interval)) => {
                if at > *newest {
                    *interval = Some(at.saturating_since(*newest));
                    *newest = at;
                }
            }
            None => self.publishers.push((id, at, None)),
        }
    }

    /// True unless a publisher's next state is due at or before `at` and has not come: a
    /// state of its `at` is still to arrive. A publisher heard once (interval unknown) or
    /// silent for longer than [`LINK_STALE`] is not waited for.
    pub fn covers(&self, at: Timestamp) -> bool {
        self.publishers.iter().all(|&(_, newest, interval)| {
            let Some(interval) = interval else {
                return true;
            };
            newest + interval > at || newest + LINK_STALE < at
        })
    }
}

#[cfg(test)]
mod test {
    use super::*;

    #[test]
    fn the_link_covers_an_instant_once_the_state_due_before_it_came() {
        let mut link = LinkCoverage::default();
        assert!(link.covers(at(100)), "nothing heard: nothing to wait for");
        link.took(0x10, at(10));
        assert!(link.covers(at(100)), "the interval is not known yet");
        link.took(0x10, at(20));
        // States every 10 ms: the one of 30 ms is due for a sample at 30 ms, not at 29 ms.
        assert!(link.covers(at(29)));
        assert!(!link.covers(at(30)));
        assert!(!link.covers(at(70)));
        assert!(link.covers(at(71)), "silent for more than 50 ms: gone");
        // An older state (a reordered frame) changes nothing.
        link.took(0x10, at(15));
        assert!(!link.covers(at(30)));
        link.took(0x10, at(30));
        assert!(link.covers(at(30)));
        // A second publisher that runs behind holds the instant back.
        link.took(0x11, at(5));
        link.took(0x11, at(15));
        assert!(!link.covers(at(30)));
        link.took(0x11, at(25));
        assert!(link.covers(at(30)));
    }

    fn at(ms: u64) -> Timestamp {
        Timestamp::new(Duration::from_millis(ms))
    }

    fn state(x: f64) -> PlantState {
        PlantState {
            position: [x, 0.0],
            ..PlantState::default()
        }
    }

    #[tokio::test(start_paused = true)]
    async fn a_sampler_waits_until_the_server_has_reached_its_instant() {
        let hub = SamplingHub::new();
        let mut server = hub.serve();
        let mut sampler = hub.sampler();
        let waiting = tokio::spawn(async move { sampler.state_at(at(5)).await });
        assert_eq!(server.requested().await, at(5));
        assert!(!waiting.is_finished());
        // Up to 4 ms is not enough; 5 ms is.
        server.advanced(at(4), [(at(3), state(3.0)), (at(4), state(4.0))]);
        tokio::task::yield_now().await;
        assert!(!waiting.is_finished());
        assert_eq!(server.requested().await, at(5), "asked again");
        server.advanced(at(5), [(at(5), state(5.0))]);
        assert_eq!(waiting.await.unwrap(), Some((at(5), state(5.0))));
        assert_eq!(hub.requests(), 2);
        // An instant already passed is answered at once with the state published up to it.
        let mut sampler = hub.sampler();
        assert_eq!(sampler.state_at(at(4)).await, Some((at(4), state(4.0))));
        assert_eq!(sampler.state_at(at(2)).await, None, "nothing before 3 ms");
        assert_eq!(hub.requests(), 2);
    }

    #[tokio::test(start_paused = true)]
    async fn without_a_server_a_sampler_gets_nothing_at_once() {
        let hub = SamplingHub::new();
        let mut sampler = hub.sampler();
        assert_eq!(sampler.state_at(at(1)).await, None, "never attached");
        let server = hub.serve();
        server.advanced(at(1), [(at(1), state(1.0))]);
        let waiting = tokio::spawn(async move { sampler.state_at(at(9)).await });
        tokio::task::yield_now().await;
        // The drive is killed while the encoders wait.
        drop(server);
        assert_eq!(waiting.await.unwrap(), None);
    }

    #[tokio::test(start_paused = true)]
    async fn a_restarted_server_replaces_the_plant() {
        let hub = SamplingHub::new();
        let old = hub.serve();
        old.advanced(at(10), [(at(10), state(1.0))]);
        let new = hub.serve();
        // The old plant's reports and its end change nothing.
        old.advanced(at(20), [(at(20), state(2.0))]);
        drop(old);
        new.advanced(at(12), [(at(12), state(0.5))]);
        let mut sampler = hub.sampler();
        assert_eq!(sampler.state_at(at(12)).await, Some((at(12), state(0.5))));
        assert_eq!(
            sampler.state_at(at(11)).await,
            None,
            "the old states are gone"
        );
    }

    #[test]
    fn the_history_covers_the_window_behind_the_latest_call() {
        let hub = SamplingHub::new();
        let server = hub.serve();
        server.advanced(at(30), (1..=30).map(|k| (at(k), state(k as f64))));
        let shared = hub.lock();
        let stamps: Vec<_> = shared.recent.iter().map(|(t, _)| *t).collect();
        assert_eq!(stamps, (20..=30).map(at).collect::<Vec<_>>());
    }
}
