//! Heartbeat producer (0x1017) and consumer (0x1016) timers, as pure code.

use std::time::Duration;

use protocol::heartbeat::NmtState;
use protocol::id::NodeId;

use crate::od::OdError;

/// The heartbeat producer: when the next heartbeat is due.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Producer {
    period: Option<Duration>,
    next_due: Option<Duration>,
    /// `Some`: the beats stay on `phase + j·period`; `None`: one period after each start.
    phase: Option<Duration>,
}

impl Producer {
    /// A producer with period `period_ms` (0 = off), first heartbeat one period after `now`.
    pub fn new(now: Duration, period_ms: u16) -> Producer {
        let mut producer = Producer::default();
        producer.configure(now, period_ms);
        producer
    }

    /// Change the period (0 = off); the next heartbeat is one new period after `now`, or with
    /// a phase the first point of its grid after `now`.
    pub fn configure(&mut self, now: Duration, period_ms: u16) {
        self.period = (period_ms > 0).then(|| Duration::from_millis(u64::from(period_ms)));
        self.next_due = self.period.map(|p| self.after(now, p));
    }

    /// Keep the beats on the grid `phase + j·period` of the node's clock from now on (`None`:
    /// one period after each start, the default).
    pub fn set_phase(&mut self, now: Duration, phase: Option<Duration>) {
        self.phase = phase;
        self.next_due = self.period.map(|p| self.after(now, p));
    }

    /// The first beat after a start at `now` with period `period`: one period on, or the
    /// first point of the phase's grid at least one period on (a node's first beats never
    /// come sooner than without a phase, while the boot's SDO traffic is at its densest).
    fn after(&self, now: Duration, period: Duration) -> Duration {
        let one_on = now + period;
        match self.phase {
            Some(phase) => protocol::heartbeat::next_on_grid(
                one_on.saturating_sub(Duration::from_nanos(1)),
                period,
                phase,
            ),
            None => one_on,
        }
    }

    /// Return the period, `None` if off.
    pub fn period(&self) -> Option<Duration> {
        self.period
    }

    /// Return when the next heartbeat is due.
    pub fn next_due(&self) -> Option<Duration> {
        self.next_due
    }

    /// Return true if a heartbeat is due at `now`, and schedule the next one.
    ///
    /// The schedule stays on its grid; after a wake-up later than a whole period the grid
    /// restarts at `now` rather than sending a burst.
    pub fn poll(&mut self, now: Duration) -> bool {
        match (self.period, self.next_due) {
            (Some(period), Some(due)) if now >= due => {
                let next = due + period;
                self.next_due = Some(match self.phase {
                    _ if next > now => next,
                    Some(phase) => protocol::heartbeat::next_on_grid(now, period, phase),
                    None => now + period,
                });
                true
            }
            _ => false,
        }
    }
}

/// One 0x1016 entry: which node is monitored and its timeout.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ConsumerEntry {
    /// The monitored node.
    pub node: NodeId,
    /// The heartbeat consumer time.
    pub timeout_ms: u16,
}

impl ConsumerEntry {
    /// Decode a 0x1016 sub-entry (bits 23..16 node, bits 15..0 time in ms).
    ///
    /// `None` for an unused entry (node 0, node above 127, or time 0).
    pub fn from_raw(raw: u32) -> Option<ConsumerEntry> {
        let node = NodeId::new(((raw >> 16) & 0xFF) as u8)?;
        let timeout_ms = (raw & 0xFFFF) as u16;
        (timeout_ms > 0).then_some(ConsumerEntry { node, timeout_ms })
    }

    /// Encode as a 0x1016 sub-entry.
    pub fn raw(self) -> u32 {
        u32::from(self.node.get()) << 16 | u32::from(self.timeout_ms)
    }
}

/// Check a new 0x1016 sub-entry against the others (CiA 301: one entry per node).
///
/// # Errors
/// [`OdError::Incompatible`] if another active entry already monitors the same node.
pub fn check_consumer_entry(
    new: u32,
    others: impl IntoIterator<Item = u32>,
) -> Result<(), OdError> {
    let Some(new) = ConsumerEntry::from_raw(new) else {
        return Ok(());
    };
    if others
        .into_iter()
        .filter_map(ConsumerEntry::from_raw)
        .any(|other| other.node == new.node)
    {
        return Err(OdError::Incompatible);
    }
    Ok(())
}

/// What the consumer noticed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ConsumerEvent {
    /// No heartbeat of `node` within its consumer time.
    Lost(NodeId),
    /// A heartbeat of `node`, lost before, arrived again.
    Restored(NodeId, NmtState),
    /// `node` sent its boot-up message.
    BootUp(NodeId),
}

#[derive(Debug, Clone, PartialEq, Eq)]
struct Monitored {
    entry: ConsumerEntry,
    last_seen: Option<Duration>,
    lost: bool,
    state: Option<NmtState>,
}

impl Monitored {
    fn deadline(&self) -> Option<Duration> {
        let timeout = Duration::from_millis(u64::from(self.entry.timeout_ms));
        match (self.last_seen, self.lost) {
            (Some(seen), false) => Some(seen + timeout),
            _ => None,
        }
    }
}

/// The heartbeat consumer: deadlines of the monitored nodes.
///
/// Monitoring of a node starts with its first heartbeat (CiA 301 §7.2.8.3.2.2), so a node that
/// never appeared is not reported lost; the master's boot timeout covers that case.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Consumer {
    monitored: Vec<Monitored>,
}

impl Consumer {
    /// A consumer of `entries` (unused entries are skipped).
    pub fn new(entries: impl IntoIterator<Item = u32>) -> Consumer {
        let mut consumer = Consumer::default();
        consumer.configure(entries);
        consumer
    }

    /// Replace the monitored set; nodes monitored before keep their last reception.
    pub fn configure(&mut self, entries: impl IntoIterator<Item = u32>) {
        let old = std::mem::take(&mut self.monitored);
        for entry in entries.into_iter().filter_map(ConsumerEntry::from_raw) {
            if self.monitored.iter().any(|m| m.entry.node == entry.node) {
                continue;
            }
            let previous = old.iter().find(|m| m.entry.node == entry.node);
            self.monitored.push(Monitored {
                entry,
                last_seen: previous.and_then(|m| m.last_seen),
                lost: previous.is_some_and(|m| m.lost),
                state: previous.and_then(|m| m.state),
            });
        }
    }

    /// Return the monitored entries.
    pub fn entries(&self) -> impl Iterator<Item = ConsumerEntry> + '_ {
        self.monitored.iter().map(|m| m.entry)
    }

    /// Return true if `node` is monitored.
    pub fn monitors(&self, node: NodeId) -> bool {
        self.monitored.iter().any(|m| m.entry.node == node)
    }

    /// Return the last state heard from `node`.
    pub fn state_of(&self, node: NodeId) -> Option<NmtState> {
        self.monitored
            .iter()
            .find(|m| m.entry.node == node)
            .and_then(|m| m.state)
    }

    /// Return true if `node` is monitored and currently lost.
    pub fn is_lost(&self, node: NodeId) -> bool {
        self.monitored
            .iter()
            .any(|m| m.entry.node == node && m.lost)
    }

    /// Record a heartbeat (or boot-up) of `node` received at `now`.
    pub fn on_heartbeat(
        &mut self,
        now: Duration,
        node: NodeId,
        state: NmtState,
    ) -> Option<ConsumerEvent> {
        let m = self.monitored.iter_mut().find(|m| m.entry.node == node)?;
        let was_lost = m.lost;
        m.last_seen = Some(now);
        m.lost = false;
        m.state = Some(state);
        if state == NmtState::BootUp {
            Some(ConsumerEvent::BootUp(node))
        } else if was_lost {
            Some(ConsumerEvent::Restored(node, state))
        } else {
            None
        }
    }

    /// Report the nodes whose deadline passed by `now` (each once per loss).
    pub fn poll(&mut self, now: Duration) -> Vec<ConsumerEvent> {
        let mut events = Vec::new();
        for m in &mut self.monitored {
            if m.deadline().is_some_and(|deadline| now > deadline) {
                m.lost = true;
                events.push(ConsumerEvent::Lost(m.entry.node));
            }
        }
        events
    }

    /// Forget all receptions (after a communication reset).
    pub fn restart(&mut self) {
        for m in &mut self.monitored {
            m.last_seen = None;
            m.lost = false;
            m.state = None;
        }
    }

    /// Return the earliest deadline.
    pub fn next_deadline(&self) -> Option<Duration> {
        self.monitored.iter().filter_map(Monitored::deadline).min()
    }
}

#[cfg(test)]
mod test {
    use super::*;

    fn ms(v: u64) -> Duration {
        Duration::from_millis(v)
    }

    fn node(raw: u8) -> NodeId {
        NodeId::new(raw).unwrap()
    }

    #[test]
    fn producer_keeps_its_grid() {
        let mut p = Producer::new(ms(5), 100);
        assert_eq!(p.next_due(), Some(ms(105)));
        assert!(!p.poll(ms(104)));
        assert!(p.poll(ms(107)));
        assert_eq!(p.next_due(), Some(ms(205)));
        // Two periods late: one heartbeat, and the grid restarts from now.
        assert!(p.poll(ms(420)));
        assert_eq!(p.next_due(), Some(ms(520)));
        assert!(!p.poll(ms(421)));
    }

    /// With a phase of 30 ms the beats stay on 30 + j·100 ms: the first after the start at
    /// 5 ms at least a period on, at 130; a late wake-up rejoins the grid at once; a new
    /// period keeps the phase (50 ms: the grid point 480 is sooner than a period after 431).
    #[test]
    fn producer_with_a_phase_stays_on_it() {
        let mut p = Producer::new(ms(5), 100);
        p.set_phase(ms(5), Some(ms(30)));
        assert_eq!(p.next_due(), Some(ms(130)));
        assert!(!p.poll(ms(129)));
        assert!(p.poll(ms(130)));
        assert_eq!(p.next_due(), Some(ms(230)));
        assert!(p.poll(ms(445)));
        assert_eq!(p.next_due(), Some(ms(530)));
        p.configure(ms(431), 50);
        assert_eq!(p.next_due(), Some(ms(530)));
        // At the phase 0 the beats are those without a phase after a start at 0.
        let mut q = Producer::new(ms(0), 100);
        q.set_phase(ms(0), Some(ms(0)));
        assert_eq!(q.next_due(), Some(ms(100)));
    }

    #[test]
    fn producer_off_and_reconfigured() {
        let mut p = Producer::new(ms(0), 0);
        assert_eq!(p.next_due(), None);
        assert!(!p.poll(ms(10_000)));
        p.configure(ms(50), 20);
        assert_eq!(p.period(), Some(ms(20)));
        assert!(p.poll(ms(70)));
    }

    #[test]
    fn consumer_entry_codec() {
        let e = ConsumerEntry::from_raw(0x0005_015E).unwrap();
        assert_eq!(e.node, node(5));
        assert_eq!(e.timeout_ms, 350);
        assert_eq!(e.raw(), 0x0005_015E);
        assert_eq!(ConsumerEntry::from_raw(0x0000_015E), None);
        assert_eq!(ConsumerEntry::from_raw(0x0005_0000), None);
        assert_eq!(ConsumerEntry::from_raw(0x0080_0010), None);
    }

    #[test]
    fn duplicate_entries_refused() {
        assert_eq!(
            check_consumer_entry(0x0005_0064, [0x0005_015E, 0]),
            Err(OdError::Incompatible)
        );
        assert_eq!(check_consumer_entry(0x0005_0064, [0x0006_015E]), Ok(()));
        // Disabling an entry is always allowed.
        assert_eq!(check_consumer_entry(0x0005_0000, [0x0005_015E]), Ok(()));
    }

    #[test]
    fn consumer_lost_once_then_restored() {
        let mut c = Consumer::new([0x0005_015E, 0]);
        // Not reported before the first heartbeat.
        assert!(c.poll(ms(10_000)).is_empty());
        assert_eq!(c.next_deadline(), None);
        assert_eq!(
            c.on_heartbeat(ms(10_000), node(5), NmtState::Operational),
            None
        );
        assert_eq!(c.next_deadline(), Some(ms(10_350)));
        assert!(c.poll(ms(10_350)).is_empty());
        assert_eq!(c.poll(ms(10_351)), vec![ConsumerEvent::Lost(node(5))]);
        assert!(c.is_lost(node(5)));
        assert!(c.poll(ms(20_000)).is_empty());
        assert_eq!(
            c.on_heartbeat(ms(20_001), node(5), NmtState::PreOperational),
            Some(ConsumerEvent::Restored(node(5), NmtState::PreOperational))
        );
        assert_eq!(c.state_of(node(5)), Some(NmtState::PreOperational));
        assert_eq!(
            c.on_heartbeat(ms(20_002), node(5), NmtState::BootUp),
            Some(ConsumerEvent::BootUp(node(5)))
        );
        // Unmonitored nodes are ignored.
        assert_eq!(c.on_heartbeat(ms(20_002), node(6), NmtState::BootUp), None);
    }

    #[test]
    fn reconfigure_keeps_history() {
        let mut c = Consumer::new([0x0005_0064]);
        c.on_heartbeat(ms(0), node(5), NmtState::Operational);
        c.configure([0x0005_00C8, 0x0007_0064]);
        assert_eq!(c.next_deadline(), Some(ms(200)));
        assert!(c.monitors(node(7)));
        c.configure([0x0007_0064]);
        assert!(!c.monitors(node(5)));
        assert_eq!(c.next_deadline(), None);
    }
}
