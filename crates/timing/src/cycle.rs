//! The control cycle, keyed by SYNC.
//!
//! A *cycle* is the interval from one observed SYNC to the next. Within it, each tracked
//! message (encoder TPDOs, drive TPDOs, the command RPDO) is expected exactly once:
//!
//! * the first frame gives the latency SYNC → frame (for the command: the controller's
//!   reaction time);
//! * none before the next SYNC is a *missing* frame (a deadline miss);
//! * more than one are *duplicates*.
//!
//! A cycle that is interrupted by lost SYNCs (a gap in the SYNC counter, or, without a counter,
//! more than 1.5 periods to the next SYNC) or by capture loss (`DROPCOUNT`) is a *gap cycle*: its
//! missing and duplicate frames are not charged, since the log cannot tell what the bus carried.
//!
//! SYNC timing is measured the way cyclictest measures wake-ups: against absolute deadlines on
//! an ideal grid of the nominal period, not only as consecutive differences. The grid is
//! anchored at the first SYNC; each SYNC is assigned to the grid slot it falls in, with slots
//! reaching from 0.1 period early to 0.9 period late, and reported lateness is relative to the
//! earliest SYNC (so it is never negative). When two SYNCs fall in one slot the earlier is
//! moved back one slot if that slot is free (a SYNC later than 0.9 period), else the later
//! moves on. Slots without a SYNC are *skipped slots* (the producer stalled); SYNCs missing from
//! the counter sequence are *lost SYNCs* (sent, but not in the log).

use std::time::Duration;

use protocol::catalogue::Catalogue;
use serde::Serialize;

use crate::stats::{
    Decimator, Distribution, DistributionSummary, RelativeDistribution, SignedDistribution,
};

/// Which messages make up the control cycle.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CycleSpec {
    /// COB-ID of SYNC (0x080).
    pub sync_id: u32,
    /// Encoder TPDOs (0x182, 0x183).
    pub encoder_ids: Vec<u32>,
    /// Drive TPDOs (0x181, 0x281).
    pub drive_tpdo_ids: Vec<u32>,
    /// The command RPDO (0x201).
    pub command_id: u32,
    /// Nominal SYNC period Ts.
    pub nominal_period: Duration,
    /// SYNC counter overflow value (0x1019); `None` infers it from the log.
    pub counter_overflow: Option<u8>,
    /// Interface that carries the control loop; `None` takes the first one a SYNC appears on.
    pub iface: Option<String>,
}

impl CycleSpec {
    /// The cycle of a message catalogue: its SYNC (COB-ID, period, counter overflow), the
    /// encoder and drive TPDOs and the drive RPDO, on any interface.
    pub fn from_catalogue(catalogue: &Catalogue) -> Self {
        let cob = |id: protocol::id::CobId| u32::from(id.raw());
        CycleSpec {
            sync_id: cob(catalogue.sync.cob_id),
            encoder_ids: vec![
                cob(catalogue.cart_encoder_tpdo1_cob_id()),
                cob(catalogue.pendulum_encoder_tpdo1_cob_id()),
            ],
            drive_tpdo_ids: vec![
                cob(catalogue.drive_tpdo1_cob_id()),
                cob(catalogue.drive_tpdo2_cob_id()),
            ],
            command_id: cob(catalogue.drive_rpdo1_cob_id()),
            nominal_period: Duration::from_micros(u64::from(catalogue.sync.period_us)),
            counter_overflow: (catalogue.sync.counter_overflow > 0)
                .then_some(catalogue.sync.counter_overflow),
            iface: None,
        }
    }
}

impl Default for CycleSpec {
    /// The default catalogue's cycle: SYNC 0x080 every 10 ms with counter 1..=240, encoders
    /// 0x182 and 0x183, drive TPDOs 0x181 and 0x281, command RPDO 0x201.
    fn default() -> Self {
        CycleSpec::from_catalogue(&Catalogue::default())
    }
}

/// What a tracked message is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Role {
    Encoder,
    DriveTpdo,
    Command,
}

impl Role {
    /// Short name for reports.
    pub const fn name(self) -> &'static str {
        match self {
            Role::Encoder => "encoder",
            Role::DriveTpdo => "drive-tpdo",
            Role::Command => "command",
        }
    }
}

/// How many worst cases and examples each stream keeps.
const KEEP: usize = 5;

/// One cycle, as an example in reports.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CycleRef {
    /// SYNC time in s (log time).
    pub sync_s: f64,
    /// SYNC counter, if the SYNC has one.
    pub counter: Option<u8>,
    /// Latency in µs (for worst cases).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub latency_us: Option<f64>,
}

#[derive(Debug, Clone)]
struct Track {
    id: u32,
    role: Role,
    latency: Distribution,
    cycles: u64,
    missing: u64,
    duplicates: u64,
    gap_cycles: u64,
    over_limit: u64,
    worst: Vec<(u64, u64, Option<u8>)>,
    missing_examples: Vec<(u64, Option<u8>)>,
}

#[derive(Debug, Clone, Copy)]
struct OpenCycle {
    sync_ns: u64,
    counter: Option<u8>,
    capture_loss: bool,
}

/// Streaming cycle analysis of one interface.
#[derive(Debug, Clone)]
pub struct CycleAnalyzer {
    spec: CycleSpec,
    period_ns: u64,
    latency_limit_ns: Option<u64>,
    tracks: Vec<Track>,
    /// Frames seen per track in the open cycle.
    seen: Vec<u32>,
    open: Option<OpenCycle>,
    syncs: u64,
    lost_syncs: u64,
    duplicate_syncs: u64,
    counter_max: u8,
    with_counter: u64,
    period: RelativeDistribution,
    /// Grid state: the anchor, the last committed slot, and the SYNC awaiting its slot.
    anchor_ns: Option<u64>,
    committed_slot: Option<i64>,
    pending: Option<(u64, i64)>,
    skipped_slots: u64,
    lateness: SignedDistribution,
    /// Least-squares sums of lateness (ns) over slot index, for the drift estimate.
    fit: [f64; 5],
    lateness_series: Option<Decimator>,
    out_of_order: u64,
}

impl CycleAnalyzer {
    /// An analyser for `spec`; `latency_limit` counts latencies over it; `series_points` > 0
    /// keeps SYNC lateness over time for plots.
    pub fn new(spec: CycleSpec, latency_limit: Option<Duration>, series_points: usize) -> Self {
        let period_ns = u64::try_from(spec.nominal_period.as_nanos())
            .unwrap_or(u64::MAX)
            .max(1);
        let mut tracks = Vec::new();
        let mut add = |id: u32, role: Role| {
            if !tracks.iter().any(|t: &Track| t.id == id) {
                tracks.push(Track {
                    id,
                    role,
                    latency: Distribution::new(),
                    cycles: 0,
                    missing: 0,
                    duplicates: 0,
                    gap_cycles: 0,
                    over_limit: 0,
                    worst: Vec::new(),
                    missing_examples: Vec::new(),
                });
            }
        };
        for &id in &spec.encoder_ids {
            add(id, Role::Encoder);
        }
        for &id in &spec.drive_tpdo_ids {
            add(id, Role::DriveTpdo);
        }
        add(spec.command_id, Role::Command);
        let seen = vec![0; tracks.len()];
        CycleAnalyzer {
            period_ns,
            latency_limit_ns: latency_limit
                .map(|d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)),
            tracks,
            seen,
            open: None,
            syncs: 0,
            lost_syncs: 0,
            duplicate_syncs: 0,
            counter_max: 0,
            with_counter: 0,
            period: RelativeDistribution::default(),
            anchor_ns: None,
            committed_slot: None,
            pending: None,
            skipped_slots: 0,
            lateness: SignedDistribution::default(),
            fit: [0.0; 5],
            lateness_series: (series_points > 0).then(|| Decimator::new(series_points)),
            out_of_order: 0,
            spec,
        }
    }

    /// The specification analysed.
    pub fn spec(&self) -> &CycleSpec {
        &self.spec
    }

    /// Whether `key` (a `canid_t`-style key) is the SYNC or a tracked message.
    pub fn is_relevant(&self, key: u32) -> bool {
        key == self.spec.sync_id || self.tracks.iter().any(|t| t.id == key)
    }

    /// Whether `key` is the SYNC.
    pub fn is_sync(&self, key: u32) -> bool {
        key == self.spec.sync_id
    }

    /// Feeds one data frame of the cycle interface.
    pub fn frame(&mut self, t_ns: u64, key: u32, payload: &[u8]) {
        if key == self.spec.sync_id {
            self.sync(t_ns, payload.first().copied());
            return;
        }
        let Some(index) = self.tracks.iter().position(|t| t.id == key) else {
            return;
        };
        let Some(open) = self.open else {
            return;
        };
        if t_ns < open.sync_ns {
            self.out_of_order += 1;
            return;
        }
        self.seen[index] += 1;
        if self.seen[index] == 1 {
            let latency = t_ns - open.sync_ns;
            let track = &mut self.tracks[index];
            track.latency.add(latency as i64);
            if self.latency_limit_ns.is_some_and(|limit| latency > limit) {
                track.over_limit += 1;
            }
            keep_worst(&mut track.worst, (latency, open.sync_ns, open.counter));
        }
    }

    /// Marks the open cycle as affected by capture loss.
    pub fn capture_loss(&mut self) {
        if let Some(open) = &mut self.open {
            open.capture_loss = true;
        }
    }

    fn sync(&mut self, t_ns: u64, counter: Option<u8>) {
        let previous = self.open;
        if let Some(prev) = previous {
            if t_ns < prev.sync_ns {
                self.out_of_order += 1;
                return;
            }
            if counter.is_some() && counter == prev.counter {
                // The same SYNC twice: not a new cycle (its answers count as duplicates).
                self.duplicate_syncs += 1;
                self.syncs += 1;
                return;
            }
        }
        self.syncs += 1;
        if let Some(c) = counter {
            self.with_counter += 1;
            self.counter_max = self.counter_max.max(c);
        }
        if let Some(prev) = previous {
            let dt = t_ns - prev.sync_ns;
            self.period.add(dt as i64);
            let periods = (dt as f64 / self.period_ns as f64).round() as u64;
            let gap = match (prev.counter, counter) {
                (Some(a), Some(b)) => {
                    let lost = self.counter_advance(a, b, periods).saturating_sub(1);
                    self.lost_syncs += lost;
                    lost > 0
                }
                // Without a counter a lost SYNC and a late one look alike: a cycle longer than
                // 1.5 periods is not charged (the grid counts the slot as skipped).
                _ => 2 * dt > 3 * self.period_ns,
            };
            self.close(prev, gap);
        }
        self.grid(t_ns);
        self.open = Some(OpenCycle {
            sync_ns: t_ns,
            counter,
            capture_loss: false,
        });
    }

    /// SYNCs sent from counter `a` to counter `b` (1 = consecutive). At a wrap the overflow is
    /// the configured one or the largest counter seen, whichever agrees better with the time
    /// elapsed (`periods`).
    fn counter_advance(&self, a: u8, b: u8, periods: u64) -> u64 {
        let (a, b) = (u64::from(a), u64::from(b));
        if b > a {
            return b - a;
        }
        let seen = u64::from(self.counter_max).max(a);
        let inferred = seen - a + b;
        match self.spec.counter_overflow {
            Some(overflow) if u64::from(overflow) >= a => {
                let configured = u64::from(overflow) - a + b;
                if configured.abs_diff(periods) <= inferred.abs_diff(periods) {
                    configured
                } else {
                    inferred
                }
            }
            _ => inferred,
        }
    }

    /// Closes the open cycle: charges missing and duplicate frames.
    fn close(&mut self, cycle: OpenCycle, lost_after: bool) {
        let gap = lost_after || cycle.capture_loss;
        for (track, seen) in self.tracks.iter_mut().zip(self.seen.iter_mut()) {
            track.cycles += 1;
            if gap {
                if *seen == 0 {
                    track.gap_cycles += 1;
                }
            } else if *seen == 0 {
                track.missing += 1;
                if track.missing_examples.len() < KEEP {
                    track.missing_examples.push((cycle.sync_ns, cycle.counter));
                }
            } else if *seen > 1 {
                track.duplicates += u64::from(*seen - 1);
            }
            *seen = 0;
        }
    }

    fn grid(&mut self, t_ns: u64) {
        let anchor = *self.anchor_ns.get_or_insert(t_ns);
        let rel = t_ns as i128 - anchor as i128;
        let period = i128::from(self.period_ns);
        // Slots reach from 0.1 period early to 0.9 period late.
        let mut slot = (rel + period / 10).div_euclid(period) as i64;
        if let Some((p_t, mut p_slot)) = self.pending.take() {
            if slot <= p_slot {
                let free_before = self.committed_slot.is_none_or(|c| p_slot - 1 > c);
                if free_before && slot == p_slot {
                    p_slot -= 1;
                } else {
                    slot = p_slot + 1;
                }
            }
            self.commit(p_t, p_slot);
        }
        self.pending = Some((t_ns, slot));
    }

    fn commit(&mut self, t_ns: u64, slot: i64) {
        let anchor = self.anchor_ns.unwrap_or(t_ns);
        if let Some(c) = self.committed_slot {
            self.skipped_slots += u64::try_from(slot - c - 1).unwrap_or(0);
        }
        self.committed_slot = Some(slot);
        let ideal = anchor as i128 + i128::from(slot) * i128::from(self.period_ns);
        let lateness = (t_ns as i128 - ideal) as i64;
        self.lateness.add(lateness);
        let (x, y) = (slot as f64, lateness as f64);
        self.fit[0] += 1.0;
        self.fit[1] += x;
        self.fit[2] += y;
        self.fit[3] += x * x;
        self.fit[4] += x * y;
        if let Some(series) = &mut self.lateness_series {
            series.push(t_ns as f64 * 1e-9, lateness as f64 * 1e-3);
        }
    }

    /// Ends the log at `last_ns`: the open cycle is evaluated if the log ran a whole period past
    /// its SYNC, the pending SYNC is committed to the grid.
    pub fn finish(&mut self, last_ns: u64) -> CycleReport {
        if let Some(open) = self.open.take() {
            if last_ns >= open.sync_ns + self.period_ns {
                self.close(open, false);
            }
        }
        if let Some((t, slot)) = self.pending.take() {
            self.commit(t, slot);
        }
        self.report()
    }

    fn report(&self) -> CycleReport {
        let to_us = 1e-3;
        // One bin width for every message, so their histograms share an axis.
        let latest = self
            .tracks
            .iter()
            .filter_map(|t| t.latency.moments().max())
            .max()
            .unwrap_or(0);
        let bin_ns = (latest as u64 / 60).max(1000);
        let earliest = self.lateness.moments().min().unwrap_or(0);
        let lateness = self.lateness.summary_shifted(earliest, to_us);
        let [n, sx, sy, sxx, sxy] = self.fit;
        let drift_ppm = (n >= 3.0 && (n * sxx - sx * sx).abs() > 0.0).then(|| {
            let slope = (n * sxy - sx * sy) / (n * sxx - sx * sx);
            slope / self.period_ns as f64 * 1e6
        });
        let series = self
            .lateness_series
            .as_ref()
            .map(|s| {
                s.points()
                    .into_iter()
                    .map(|(t, l)| (t, l - earliest as f64 * to_us))
                    .collect()
            })
            .unwrap_or_default();
        let period_deviation_us = match (self.period.moments().min(), self.period.moments().max()) {
            (Some(min), Some(max)) => {
                let nominal = self.period_ns as i64;
                Some((nominal - min).max(max - nominal) as f64 * to_us)
            }
            _ => None,
        };
        CycleReport {
            sync_id: self.spec.sync_id,
            nominal_period_us: self.period_ns as f64 * to_us,
            syncs: self.syncs,
            syncs_with_counter: self.with_counter,
            lost_syncs: self.lost_syncs,
            duplicate_syncs: self.duplicate_syncs,
            skipped_slots: self.skipped_slots,
            period_us: self.period.summary(to_us),
            period_deviation_us,
            lateness_us: lateness,
            jitter_us: lateness.map(|l| l.max - l.min),
            drift_ppm,
            out_of_order: self.out_of_order,
            streams: self
                .tracks
                .iter()
                .map(|t| StreamReport {
                    id: t.id,
                    role: t.role,
                    cycles: t.cycles,
                    received: t.latency.count(),
                    missing: t.missing,
                    duplicates: t.duplicates,
                    gap_cycles: t.gap_cycles,
                    over_limit: self.latency_limit_ns.map(|_| t.over_limit),
                    latency_us: t.latency.summary(to_us),
                    worst: t
                        .worst
                        .iter()
                        .map(|&(latency, sync, counter)| CycleRef {
                            sync_s: sync as f64 * 1e-9,
                            counter,
                            latency_us: Some(latency as f64 * to_us),
                        })
                        .collect(),
                    missing_examples: t
                        .missing_examples
                        .iter()
                        .map(|&(sync, counter)| CycleRef {
                            sync_s: sync as f64 * 1e-9,
                            counter,
                            latency_us: None,
                        })
                        .collect(),
                    latency_histogram: histogram_bins(&t.latency, bin_ns),
                })
                .collect(),
            lateness_series: series,
        }
    }
}

/// Linear bins of `width_ns` over a latency distribution, as `(low_us, high_us, count)`.
fn histogram_bins(d: &Distribution, width_ns: u64) -> Vec<(f64, f64, u64)> {
    d.bins(width_ns)
        .into_iter()
        .map(|(lo, hi, n)| (lo as f64 * 1e-3, hi as f64 * 1e-3, n))
        .collect()
}

fn keep_worst(worst: &mut Vec<(u64, u64, Option<u8>)>, entry: (u64, u64, Option<u8>)) {
    if worst.len() == KEEP && worst.last().is_some_and(|w| w.0 >= entry.0) {
        return;
    }
    let at = worst.partition_point(|w| w.0 >= entry.0);
    worst.insert(at, entry);
    worst.truncate(KEEP);
}

/// Cycle figures.
#[derive(Debug, Clone, Serialize)]
pub struct CycleReport {
    /// COB-ID of SYNC.
    pub sync_id: u32,
    pub nominal_period_us: f64,
    /// SYNC frames (duplicates included).
    pub syncs: u64,
    /// SYNC frames that carried a counter byte.
    pub syncs_with_counter: u64,
    /// SYNCs missing from the counter sequence (or, without a counter, from the time grid).
    pub lost_syncs: u64,
    /// The same SYNC counter twice in a row.
    pub duplicate_syncs: u64,
    /// Grid slots without a SYNC (lost or never sent).
    pub skipped_slots: u64,
    /// Consecutive SYNC differences.
    pub period_us: Option<DistributionSummary>,
    /// Largest |period − Ts|.
    pub period_deviation_us: Option<f64>,
    /// Lateness against the ideal grid through the earliest SYNC.
    pub lateness_us: Option<DistributionSummary>,
    /// Peak-to-peak lateness (the SYNC jitter).
    pub jitter_us: Option<f64>,
    /// Slope of lateness over time: the SYNC clock's rate error against the log's clock.
    pub drift_ppm: Option<f64>,
    /// Frames whose timestamp was before the SYNC they followed (ignored).
    pub out_of_order: u64,
    pub streams: Vec<StreamReport>,
    /// `(time s, lateness µs)`, decimated; for plots, not serialised.
    #[serde(skip)]
    pub lateness_series: Vec<(f64, f64)>,
}

/// Figures of one tracked message.
#[derive(Debug, Clone, Serialize)]
pub struct StreamReport {
    pub id: u32,
    pub role: Role,
    /// Cycles evaluated (closed by a following SYNC).
    pub cycles: u64,
    /// Cycles in which the message came.
    pub received: u64,
    /// Cycles without it (deadline misses).
    pub missing: u64,
    /// Extra frames within one cycle.
    pub duplicates: u64,
    /// Cycles without it that a SYNC gap or capture loss interrupted (not charged).
    pub gap_cycles: u64,
    /// Latencies over the configured limit (`None` without a limit).
    pub over_limit: Option<u64>,
    /// SYNC → first frame of the cycle.
    pub latency_us: Option<DistributionSummary>,
    /// The worst latencies, worst first.
    pub worst: Vec<CycleRef>,
    /// The first cycles in which the message was missing.
    pub missing_examples: Vec<CycleRef>,
    /// `(low µs, high µs, count)`; for plots, not serialised.
    #[serde(skip)]
    pub latency_histogram: Vec<(f64, f64, u64)>,
}

#[cfg(test)]
mod test {
    use super::*;

    const MS: u64 = 1_000_000;
    const US: u64 = 1_000;

    fn analyzer() -> CycleAnalyzer {
        CycleAnalyzer::new(CycleSpec::default(), Some(Duration::from_millis(2)), 0)
    }

    /// SYNC at `t`, then each tracked frame at the given offsets.
    fn cycle(a: &mut CycleAnalyzer, t: u64, counter: u8, answers: &[(u32, u64)]) {
        a.frame(t, 0x080, &[counter]);
        for &(id, offset) in answers {
            a.frame(t + offset, id, &[0; 4]);
        }
    }

    fn full(offset_command: u64) -> Vec<(u32, u64)> {
        vec![
            (0x181, 100 * US),
            (0x281, 200 * US),
            (0x182, 300 * US),
            (0x183, 400 * US),
            (0x201, offset_command),
        ]
    }

    fn stream(r: &CycleReport, id: u32) -> &StreamReport {
        r.streams.iter().find(|s| s.id == id).unwrap()
    }

    #[test]
    fn clean_cycles() {
        let mut a = analyzer();
        for k in 0..10 {
            cycle(
                &mut a,
                1000 * MS + k * 10 * MS,
                (k + 1) as u8,
                &full(900 * US),
            );
        }
        let r = a.finish(1000 * MS + 100 * MS);
        assert_eq!((r.syncs, r.lost_syncs, r.skipped_slots), (10, 0, 0));
        let command = stream(&r, 0x201);
        // The last cycle is closed too: the log ran one period past its SYNC.
        assert_eq!(
            (command.cycles, command.received, command.missing),
            (10, 10, 0)
        );
        let latency = command.latency_us.unwrap();
        assert_eq!((latency.min, latency.max), (900.0, 900.0));
        assert_eq!(r.jitter_us, Some(0.0));
        assert_eq!(r.period_deviation_us, Some(0.0));
        assert_eq!(command.over_limit, Some(0));
    }

    /// Counters 1, 2, 3, 6, 7: SYNCs 4 and 5 were lost. The cycle of SYNC 3 spans the gap, so
    /// its missing answers are not charged; the grid shows two skipped slots.
    #[test]
    fn gap_in_sync_counter() {
        let mut a = analyzer();
        let t0 = 5000 * MS;
        for (slot, counter) in [(0u64, 1u8), (1, 2), (2, 3), (5, 6), (6, 7)] {
            let answers = if counter == 3 { vec![] } else { full(900 * US) };
            cycle(&mut a, t0 + slot * 10 * MS, counter, &answers);
        }
        let r = a.finish(t0 + 65 * MS);
        assert_eq!(r.lost_syncs, 2);
        assert_eq!(r.skipped_slots, 2);
        assert_eq!(r.syncs, 5);
        assert_eq!(r.jitter_us, Some(0.0));
        let command = stream(&r, 0x201);
        assert_eq!(command.missing, 0);
        assert_eq!(command.gap_cycles, 1);
        // The open last cycle (SYNC 7 at 60 ms, log ends 65 ms) is not evaluated.
        assert_eq!(command.cycles, 4);
    }

    /// Counter wrap 239, 240, 1, 2 is not a gap; 240 → 2 is one lost SYNC.
    #[test]
    fn counter_wrap() {
        let mut a = analyzer();
        for (k, c) in [239u8, 240, 1, 2].into_iter().enumerate() {
            cycle(&mut a, k as u64 * 10 * MS, c, &full(500 * US));
        }
        assert_eq!(a.finish(40 * MS).lost_syncs, 0);

        let mut a = analyzer();
        for (slot, c) in [(0u64, 239u8), (1, 240), (3, 2)] {
            cycle(&mut a, slot * 10 * MS, c, &full(500 * US));
        }
        assert_eq!(a.finish(40 * MS).lost_syncs, 1);

        // A producer with overflow 100 (not the configured 240): 99, 100, 1 is consecutive.
        let mut a = analyzer();
        for (k, c) in [99u8, 100, 1, 2].into_iter().enumerate() {
            cycle(&mut a, k as u64 * 10 * MS, c, &full(500 * US));
        }
        assert_eq!(a.finish(40 * MS).lost_syncs, 0);
    }

    /// The command of the third cycle comes 2.5 ms after SYNC instead of 0.9 ms: the latency
    /// maximum is 2500 µs, one latency is over the 2 ms limit, and it is the worst one listed.
    #[test]
    fn late_command() {
        let mut a = analyzer();
        for k in 0..5u64 {
            let command = if k == 2 { 2500 * US } else { 900 * US };
            cycle(&mut a, k * 10 * MS, (k + 1) as u8, &full(command));
        }
        let r = a.finish(50 * MS);
        let command = stream(&r, 0x201);
        let latency = command.latency_us.unwrap();
        assert_eq!(latency.max, 2500.0);
        assert_eq!(latency.min, 900.0);
        // (4 · 900 + 2500) / 5 = 1220.
        assert!((latency.mean - 1220.0).abs() < 1e-9);
        assert_eq!(command.over_limit, Some(1));
        assert_eq!(command.worst[0].counter, Some(3));
        assert_eq!(command.worst[0].latency_us, Some(2500.0));
        assert_eq!(command.missing, 0);
    }

    /// The pendulum encoder (0x183) is silent in cycle 2: one deadline miss, with its SYNC.
    #[test]
    fn missing_encoder_frame() {
        let mut a = analyzer();
        for k in 0..4u64 {
            let mut answers = full(900 * US);
            if k == 1 {
                answers.retain(|&(id, _)| id != 0x183);
            }
            cycle(&mut a, k * 10 * MS, (k + 1) as u8, &answers);
        }
        let r = a.finish(40 * MS);
        let encoder = stream(&r, 0x183);
        assert_eq!(
            (encoder.cycles, encoder.received, encoder.missing),
            (4, 3, 1)
        );
        assert_eq!(encoder.missing_examples[0].counter, Some(2));
        assert_eq!(encoder.missing_examples[0].sync_s, 0.01);
        assert_eq!(stream(&r, 0x182).missing, 0);
    }

    /// Two commands in one cycle: one duplicate; latency from the first.
    #[test]
    fn duplicate_commands() {
        let mut a = analyzer();
        let mut answers = full(900 * US);
        answers.push((0x201, 1500 * US));
        cycle(&mut a, 0, 1, &answers);
        cycle(&mut a, 10 * MS, 2, &full(900 * US));
        let r = a.finish(20 * MS);
        let command = stream(&r, 0x201);
        assert_eq!(command.duplicates, 1);
        assert_eq!(command.latency_us.unwrap().max, 900.0);
    }

    /// Capture loss inside a cycle: its missing frame is not charged.
    #[test]
    fn capture_loss_excuses_missing_frames() {
        let mut a = analyzer();
        cycle(&mut a, 0, 1, &[(0x181, 100 * US)]);
        a.capture_loss();
        cycle(&mut a, 10 * MS, 2, &full(900 * US));
        let r = a.finish(20 * MS);
        let command = stream(&r, 0x201);
        assert_eq!((command.missing, command.gap_cycles), (0, 1));
    }

    /// Lateness on the grid, SYNCs without counter at 0, 10.3, 20, 39.5 and 40 ms. The one at
    /// 39.5 ms is 9.5 ms late for slot 3 (30 ms): it first falls in slot 4, but the SYNC at
    /// 40 ms claims slot 4 and slot 3 is free, so it moves back. Lateness: 0, 0.3, 0, 9.5, 0 ms;
    /// no slot is skipped; jitter (peak-to-peak) 9.5 ms. Consecutive differences 10.3, 9.7,
    /// 19.5, 0.5 ms: the largest deviation from 10 ms is 9.5 ms.
    #[test]
    fn lateness_on_the_grid() {
        let mut a = analyzer();
        for t in [0, 10_300 * US, 20 * MS, 39_500 * US, 40 * MS] {
            a.frame(t, 0x080, &[]);
        }
        let r = a.finish(50 * MS);
        let lateness = r.lateness_us.unwrap();
        assert_eq!((lateness.min, lateness.max), (0.0, 9500.0));
        assert_eq!(lateness.count, 5);
        assert!((lateness.mean - 1960.0).abs() < 1e-9);
        assert_eq!(r.skipped_slots, 0);
        assert_eq!(r.lost_syncs, 0);
        assert_eq!(r.jitter_us, Some(9500.0));
        assert_eq!(r.period_deviation_us, Some(9500.0));
    }

    /// A first SYNC that is late makes the others look early: lateness is reported relative to
    /// the earliest, so the late one shows as +400 µs and the rest as 0.
    #[test]
    fn lateness_is_relative_to_the_earliest_sync() {
        let mut a = analyzer();
        for (k, t) in [400 * US, 10 * MS, 20 * MS, 30 * MS]
            .into_iter()
            .enumerate()
        {
            a.frame(t, 0x080, &[k as u8 + 1]);
        }
        let r = a.finish(40 * MS);
        let lateness = r.lateness_us.unwrap();
        assert_eq!((lateness.min, lateness.max), (0.0, 400.0));
        assert_eq!(r.jitter_us, Some(400.0));
    }

    /// A producer that sleeps 10 ms after its work drifts: period 10.01 ms on a 10 ms grid is a
    /// rate error of +1000 ppm, and lateness grows by 10 µs per cycle (99 cycles: 990 µs).
    #[test]
    fn relative_sleep_drifts_off_the_grid() {
        let mut a = analyzer();
        for k in 0..100u64 {
            a.frame(k * 10_010 * US, 0x080, &[(k % 240 + 1) as u8]);
        }
        let r = a.finish(100 * 10_010 * US);
        assert!(
            (r.drift_ppm.unwrap() - 1000.0).abs() < 1e-6,
            "{:?}",
            r.drift_ppm
        );
        assert_eq!(r.lateness_us.unwrap().max, 990.0);
        assert_eq!(r.skipped_slots, 0);
    }

    /// A stalled producer: counters consecutive but 25 ms between two SYNCs. No SYNC is lost;
    /// the SYNC at 35 ms is 5 ms late for slot 3 (30 ms) and slot 2 (20 ms) stays empty.
    #[test]
    fn stall_skips_a_slot_without_losing_a_sync() {
        let mut a = analyzer();
        for (t, c) in [(0, 1u8), (10 * MS, 2), (35 * MS, 3), (40 * MS, 4)] {
            cycle(&mut a, t, c, &full(900 * US));
        }
        let r = a.finish(50 * MS);
        assert_eq!(r.lost_syncs, 0);
        assert_eq!(r.skipped_slots, 1);
        let lateness = r.lateness_us.unwrap();
        assert_eq!(lateness.max, 5000.0);
        assert_eq!(stream(&r, 0x201).missing, 0);
    }

    #[test]
    fn spec_follows_the_catalogue() {
        let spec = CycleSpec::default();
        assert_eq!(spec.sync_id, 0x080);
        assert_eq!(spec.encoder_ids, [0x182, 0x183]);
        assert_eq!(spec.drive_tpdo_ids, [0x181, 0x281]);
        assert_eq!(spec.command_id, 0x201);
        assert_eq!(spec.nominal_period, Duration::from_millis(10));
        assert_eq!(spec.counter_overflow, Some(240));
        let mut catalogue = Catalogue::default();
        catalogue.nodes.drive = protocol::id::NodeId::new(5).unwrap();
        catalogue.sync.counter_overflow = 0;
        catalogue.sync.period_us = 2_000;
        let spec = CycleSpec::from_catalogue(&catalogue);
        assert_eq!(spec.drive_tpdo_ids, [0x185, 0x285]);
        assert_eq!(spec.command_id, 0x205);
        assert_eq!(spec.counter_overflow, None);
        assert_eq!(spec.nominal_period, Duration::from_millis(2));
    }
}
