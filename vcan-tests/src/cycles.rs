//! The control cycle read off a control-bus log: one cycle per SYNC, up to the next SYNC.
//!
//! An independent check of what `controller timing` and the controller's telemetry report:
//! lost SYNCs (gaps in the SYNC counter), cycles without both encoder frames, cycles without
//! exactly one command.

use std::time::Duration;

use crate::candump::Log;
use crate::canopen::{Nodes, SYNC};

/// One control cycle.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Cycle {
    /// Receive time of its SYNC.
    pub sync_time: Duration,
    /// The SYNC counter (None: a SYNC without counter).
    pub counter: Option<u8>,
    /// How many frames of each encoder TPDO arrived in the cycle.
    pub encoder_frames: [usize; 2],
    /// How many commands (drive RPDO1) were sent in the cycle.
    pub commands: usize,
}

impl Cycle {
    /// Both encoders answered the SYNC.
    pub fn has_both_encoders(&self) -> bool {
        self.encoder_frames.iter().all(|&n| n >= 1)
    }
}

/// The cycles of a log and what is wrong with them.
#[derive(Debug, Clone, Default)]
pub struct CycleReport {
    pub cycles: Vec<Cycle>,
    /// SYNCs missing by the counter (sum of the gaps).
    pub lost_syncs: usize,
    /// Indices (into `cycles`) of cycles without a frame from both encoders.
    pub missing_encoder: Vec<usize>,
    /// Indices of cycles without a command.
    pub missing_command: Vec<usize>,
    /// Indices of cycles with more than one command.
    pub duplicate_command: Vec<usize>,
    /// Largest interval between consecutive SYNCs.
    pub max_sync_interval: Duration,
}

/// The counter that follows `counter` with overflow value `overflow` (1..=overflow).
pub fn next_counter(counter: u8, overflow: u8) -> u8 {
    if counter >= overflow { 1 } else { counter + 1 }
}

/// Analyse the cycles whose SYNC falls in `[from, until)`; the last cycle ends at the next SYNC
/// or at `until`.
pub fn analyse(
    log: &Log,
    nodes: &Nodes,
    overflow: u8,
    from: Duration,
    until: Duration,
) -> CycleReport {
    let encoders = nodes.encoder_tpdos();
    let command = nodes.drive_rpdo1();
    let mut report = CycleReport::default();
    let mut current: Option<Cycle> = None;
    // In time order: on vcan, frames sent on two CPUs at once can reach candump in the other
    // order than their kernel timestamps say; the timestamps tell which cycle a frame is in.
    let mut records: Vec<_> = log
        .records
        .iter()
        .filter(|r| r.time >= from && r.time < until)
        .collect();
    records.sort_by_key(|r| r.time);
    for record in records {
        let Some(id) = record.standard_id() else {
            continue;
        };
        if id == SYNC {
            if let Some(done) = current.take() {
                report.cycles.push(done);
            }
            current = Some(Cycle {
                sync_time: record.time,
                counter: record.data.first().copied(),
                encoder_frames: [0, 0],
                commands: 0,
            });
        } else if let Some(cycle) = current.as_mut() {
            if id == encoders[0] {
                cycle.encoder_frames[0] += 1;
            } else if id == encoders[1] {
                cycle.encoder_frames[1] += 1;
            } else if id == command {
                cycle.commands += 1;
            }
        }
    }
    report.cycles.extend(current);
    for pair in report.cycles.windows(2) {
        let interval = pair[1].sync_time.saturating_sub(pair[0].sync_time);
        report.max_sync_interval = report.max_sync_interval.max(interval);
        if let (Some(a), Some(b)) = (pair[0].counter, pair[1].counter) {
            let mut expected = next_counter(a, overflow);
            let mut lost = 0;
            while expected != b && lost < usize::from(overflow) {
                expected = next_counter(expected, overflow);
                lost += 1;
            }
            report.lost_syncs += lost;
        }
    }
    for (index, cycle) in report.cycles.iter().enumerate() {
        if !cycle.has_both_encoders() {
            report.missing_encoder.push(index);
        }
        match cycle.commands {
            0 => report.missing_command.push(index),
            1 => {}
            _ => report.duplicate_command.push(index),
        }
    }
    report
}

#[cfg(test)]
mod test {
    use super::*;

    const LOG: &str = "\
(10.000000) vcan0 080#01
(10.000300) vcan0 182#00000000
(10.000400) vcan0 183#00000000
(10.001000) vcan0 201#0F0000000000
(10.010000) vcan0 080#02
(10.010300) vcan0 182#00000000
(10.011000) vcan0 201#0F0000000000
(10.012000) vcan0 201#0F0000000000
(10.030000) vcan0 080#04
(10.030300) vcan0 182#00000000
(10.030400) vcan0 183#00000000
(10.040000) vcan0 080#F0
(10.040100) vcan0 183#00000000
(10.040200) vcan0 182#00000000
(10.040300) vcan0 201#0F0000000000
(10.050000) vcan0 080#01
";

    fn report() -> CycleReport {
        let log = Log::parse(LOG, true);
        analyse(
            &log,
            &Nodes::default(),
            240,
            Duration::from_secs(10),
            Duration::from_secs(11),
        )
    }

    #[test]
    fn counts_each_cycle() {
        let report = report();
        assert_eq!(report.cycles.len(), 5);
        assert_eq!(report.cycles[0].encoder_frames, [1, 1]);
        assert_eq!(report.cycles[1].encoder_frames, [1, 0]);
        assert_eq!(report.cycles[1].commands, 2);
        assert_eq!(report.cycles[3].counter, Some(0xF0));
    }

    #[test]
    fn finds_lost_syncs_missing_frames_and_duplicates() {
        let report = report();
        // 02 -> 04 loses 03; 04 -> F0 loses 05..=EF (235); F0 -> 01 wraps without a loss.
        assert_eq!(report.lost_syncs, 1 + 235);
        assert_eq!(report.missing_encoder, [1, 4]);
        assert_eq!(report.missing_command, [2, 4]);
        assert_eq!(report.duplicate_command, [1]);
        assert_eq!(report.max_sync_interval, Duration::from_millis(20));
    }

    #[test]
    fn a_frame_belongs_to_the_cycle_its_timestamp_is_in() {
        // The encoder frame stamped just before SYNC 02 reached candump just after it.
        let text = "\
(10.000000) vcan0 080#01
(10.000300) vcan0 182#00000000
(10.010000) vcan0 080#02
(10.009900) vcan0 183#00000000
(10.010300) vcan0 182#00000000
(10.010400) vcan0 183#00000000
";
        let log = Log::parse(text, true);
        let report = analyse(
            &log,
            &Nodes::default(),
            240,
            Duration::from_secs(10),
            Duration::from_secs(11),
        );
        assert_eq!(report.cycles[0].encoder_frames, [1, 1]);
        assert_eq!(report.cycles[1].encoder_frames, [1, 1]);
    }

    #[test]
    fn counter_wraps_at_the_overflow_value() {
        assert_eq!(next_counter(240, 240), 1);
        assert_eq!(next_counter(7, 240), 8);
        assert_eq!(next_counter(5, 5), 1);
    }
}
