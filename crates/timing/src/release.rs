//! When a message was released, as far as a log can tell: the figures the response-time
//! analysis takes its jitter and its measured worst cases from.
//!
//! A message's response time counts from its release (the moment its producer queued it) to the
//! end of its transmission. A log has only the ends. Two kinds of release are read from it:
//!
//! * **On a grid**: a producer whose timer runs on a fixed grid of its period (SYNC, heartbeats,
//!   event-timer PDOs; CiA 301 keeps these on their grid). The grid's period is the stream's
//!   period rounded to whole milliseconds (CiA 301's timers count milliseconds; below 1 ms, to
//!   whole microseconds), its phase that of the frame that started the earliest against it:
//!   that frame is taken as sent the moment it was released. A period outside ±25 % of the
//!   grid's (a lost frame, a timer restarted by a reconfiguration) ends the grid, and a new one
//!   starts once [`SHIFT_FRAMES`] periods in a row agree within 1 % (frames before that are on
//!   no grid and not counted), as
//!   does a shift of phase that [`SHIFT_FRAMES`] frames in a row share (a restarted timer:
//!   measured against the old grid, one such restart reads as milliseconds of lateness of
//!   every later frame, and against the previous frame as one long period). The measured
//!   worst case is the latest end against the grid.
//! * **On a trigger**: a message sent in reaction to a frame (a SYNC's PDOs, the command); the
//!   release is counted from the trigger's end, and the measured worst case is the cycle's
//!   latency, which [`crate::cycle`] measures.
//!
//! The jitter is what the log shows of the release itself: the latest release seen, against the
//! grid or the trigger. A release is seen only where a frame started on an idle bus
//! ([`starts_on_idle_bus`]); a frame that started right behind another may have waited any
//! time before, and what it waited is queuing, which the analysis adds itself. A bound below
//! a measured worst case therefore means the bus held more than the analysis knew of (frames
//! outside the periodic set, a producer late where the log could not see it): a finding.
//!
//! Pure: ends, transmission times and flags in, figures out.

/// Slack on top of the 3-bit intermission before a frame counts as started on an idle bus, in
/// ns: candump stamps microseconds.
pub const IDLE_SLACK_NS: u64 = 2_000;

/// Whether a frame that ended at `end_ns` after `transmission_ns` on the wire started on an
/// idle bus, the previous frame having ended at `previous_end_ns`, at `bit_ns` per bit.
pub fn starts_on_idle_bus(
    end_ns: u64,
    transmission_ns: u64,
    previous_end_ns: Option<u64>,
    bit_ns: u64,
) -> bool {
    let start = end_ns.saturating_sub(transmission_ns);
    previous_end_ns.is_none_or(|previous| start > previous + 3 * bit_ns + IDLE_SLACK_NS)
}

/// The grid period of a stream whose frames are `period_ns` apart: whole ms from 1 ms on,
/// whole µs below.
pub fn grid_period_ns(period_ns: u64) -> u64 {
    let unit = if period_ns >= 1_000_000 {
        1_000_000
    } else {
        1_000
    };
    (period_ns + unit / 2) / unit * unit
}

/// One frame of a stream, as the grid needs it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Sent {
    end_ns: u64,
    transmission_ns: u64,
    idle: bool,
}

/// Lateness figures of one stretch of a grid, in ns against its slot times.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Stretch {
    earliest_start: i64,
    latest_end: i64,
    latest_idle_start: Option<i64>,
}

/// Frames in a row that must share a shifted phase before the grid follows them.
pub const SHIFT_FRAMES: usize = 3;

/// A stream's release grid and its frames' lateness against it.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Grid {
    period_ns: u64,
    anchor_ns: u64,
    slot: u64,
    previous: Option<Sent>,
    /// The lateness of the last frame on the grid's phase, ns.
    settled_ns: i64,
    /// Frames off the grid's phase by more than 1 % of the period, with their slots, held
    /// until it is clear whether they were late or the timer restarted.
    shifted: Vec<(Sent, u64)>,
    /// Periods in a row off the grid's by more than 1 %.
    odd_periods: usize,
    /// Without a grid: the last frames, their periods within 1 % of each other.
    pending: Vec<Sent>,
    stretch: Option<Stretch>,
    worst_response_ns: Option<u64>,
    worst_release_ns: Option<u64>,
}

impl Grid {
    /// Takes a frame that ended at `end_ns`, `transmission_ns` on the wire, started on an idle
    /// bus or not.
    ///
    /// A frame off the grid's phase by more than 1 % of the period is late, unless
    /// [`SHIFT_FRAMES`] frames in a row share the new phase: then the timer was restarted
    /// (CiA 301 restarts a producer whose period is written) and a new grid starts at the
    /// first of them. A period outside ±25 % of the grid's, or [`SHIFT_FRAMES`] periods in a
    /// row off it by more than 1 %, end the grid; a new one starts once as many periods agree.
    pub fn frame(&mut self, end_ns: u64, transmission_ns: u64, idle: bool) {
        let sent = Sent {
            end_ns,
            transmission_ns,
            idle,
        };
        if self.period_ns == 0 {
            self.lock(sent);
            return;
        }
        let Some(previous) = self.previous.replace(sent) else {
            return;
        };
        let period = end_ns.saturating_sub(previous.end_ns);
        let odd = period.abs_diff(self.period_ns) > self.period_ns / 100;
        self.odd_periods = if odd { self.odd_periods + 1 } else { 0 };
        // Periods off the grid's in a row are not a late frame (late, then early) but a timer
        // of another period.
        let on_grid = 4 * period >= 3 * self.period_ns
            && 4 * period <= 5 * self.period_ns
            && self.odd_periods < SHIFT_FRAMES;
        if !on_grid {
            self.flush_shifted();
            self.close();
            self.period_ns = 0;
            self.odd_periods = 0;
            self.pending.clear();
            self.lock(sent);
            return;
        }
        self.slot += 1;
        let slot = self.slot;
        let tolerance = (self.period_ns / 100) as i64;
        let late = self.late_end(sent, slot);
        if (late - self.settled_ns).abs() <= tolerance {
            self.flush_shifted();
            self.add(sent, slot);
            self.settled_ns = late;
            return;
        }
        let with_shifted = self.shifted.first().is_some_and(|&(first, first_slot)| {
            (late - self.late_end(first, first_slot)).abs() <= tolerance
        });
        if !with_shifted {
            self.flush_shifted();
        }
        self.shifted.push((sent, slot));
        if self.shifted.len() == SHIFT_FRAMES {
            let shifted = std::mem::take(&mut self.shifted);
            self.close();
            self.restart(shifted[0].0.end_ns);
            for (k, &(frame, _)) in shifted.iter().enumerate() {
                self.slot = k as u64;
                self.add(frame, self.slot);
            }
            self.settled_ns = self.late_end(sent, self.slot);
        }
    }

    /// Without a grid: a new one once [`SHIFT_FRAMES`] periods in a row agree within 1 %,
    /// through the first of their frames.
    fn lock(&mut self, sent: Sent) {
        if let [first, second, ..] = self.pending[..] {
            let reference = second.end_ns.saturating_sub(first.end_ns);
            let period = sent
                .end_ns
                .saturating_sub(self.pending[self.pending.len() - 1].end_ns);
            if period.abs_diff(reference) > reference / 100 {
                let last = self.pending[self.pending.len() - 1];
                self.pending.clear();
                self.pending.push(last);
            }
        }
        self.pending.push(sent);
        if self.pending.len() <= SHIFT_FRAMES {
            return;
        }
        let pending = std::mem::take(&mut self.pending);
        let period = grid_period_ns(pending[1].end_ns.saturating_sub(pending[0].end_ns));
        if period == 0 {
            return;
        }
        self.period_ns = period;
        self.restart(pending[0].end_ns);
        for (k, &frame) in pending.iter().enumerate() {
            self.add(frame, k as u64);
        }
        self.slot = (pending.len() - 1) as u64;
        self.settled_ns = self.late_end(sent, self.slot);
        self.previous = Some(sent);
    }

    /// A new grid through a frame that ended at `anchor_ns`.
    fn restart(&mut self, anchor_ns: u64) {
        self.anchor_ns = anchor_ns;
        self.slot = 0;
        self.settled_ns = 0;
    }

    fn late_end(&self, sent: Sent, slot: u64) -> i64 {
        let ideal = i128::from(self.anchor_ns) + i128::from(slot) * i128::from(self.period_ns);
        (i128::from(sent.end_ns) - ideal) as i64
    }

    /// Counts the held frames as late frames of the grid.
    fn flush_shifted(&mut self) {
        for (frame, slot) in std::mem::take(&mut self.shifted) {
            self.add(frame, slot);
        }
    }

    fn add(&mut self, sent: Sent, slot: u64) {
        let late_end = self.late_end(sent, slot);
        let late_start = late_end - sent.transmission_ns as i64;
        let stretch = self.stretch.get_or_insert(Stretch {
            earliest_start: late_start,
            latest_end: late_end,
            latest_idle_start: None,
        });
        stretch.earliest_start = stretch.earliest_start.min(late_start);
        stretch.latest_end = stretch.latest_end.max(late_end);
        if sent.idle {
            stretch.latest_idle_start = Some(
                stretch
                    .latest_idle_start
                    .map_or(late_start, |l| l.max(late_start)),
            );
        }
    }

    /// Folds the open stretch into the worst figures.
    fn close(&mut self) {
        if let Some(s) = self.stretch.take() {
            let response = (s.latest_end - s.earliest_start).max(0) as u64;
            let release = s
                .latest_idle_start
                .map_or(0, |l| (l - s.earliest_start).max(0) as u64);
            self.worst_response_ns =
                Some(self.worst_response_ns.map_or(response, |w| w.max(response)));
            self.worst_release_ns = Some(self.worst_release_ns.map_or(release, |w| w.max(release)));
        }
    }

    /// The figures so far: `(worst response, latest release seen)` in ns against the grid;
    /// `None` before two frames.
    pub fn figures(&self) -> Option<(u64, u64)> {
        let mut grid = self.clone();
        grid.flush_shifted();
        grid.close();
        grid.worst_response_ns.zip(grid.worst_release_ns)
    }
}

#[cfg(test)]
mod test {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn periods_round_to_the_timer_unit() {
        assert_eq!(grid_period_ns(99_999_600), 100 * MS);
        assert_eq!(grid_period_ns(100_400_000), 100 * MS);
        assert_eq!(grid_period_ns(250_400), 250_000);
        assert_eq!(grid_period_ns(0), 0);
    }

    /// Heartbeats 100 ms apart, 65 µs each, the sixth 1.2 ms late behind other frames (not
    /// idle), the eighth 300 µs late on an idle bus: the worst response is 1.2 ms + 65 µs, the
    /// latest release seen 300 µs. A late frame does not move the grid: the next is on time.
    #[test]
    fn lateness_against_the_grid_not_the_previous_frame() {
        let mut grid = Grid::default();
        let late = [0, 0, 0, 0, 0, 1_200_000, 0, 300_000, 0];
        for (k, &l) in late.iter().enumerate() {
            grid.frame(5 * MS + k as u64 * 100 * MS + l, 65_000, l != 1_200_000);
        }
        assert_eq!(grid.figures(), Some((1_265_000, 300_000)));
    }

    /// A restarted timer (28 ms, then 100 ms periods) starts a new grid; the first frame's
    /// grid does not charge the others 72 ms of lateness.
    #[test]
    fn a_restarted_timer_starts_a_new_grid() {
        let mut grid = Grid::default();
        grid.frame(0, 65_000, true);
        for k in 0..5 {
            grid.frame(28 * MS + k * 100 * MS, 65_000, true);
        }
        assert_eq!(grid.figures(), Some((65_000, 0)));
    }

    /// A timer restarted 2.4 ms after a heartbeat (its period written): every later frame is
    /// 2.4 ms off the old grid. That is a new grid, not 2.4 ms of lateness; two frames in a
    /// row 2.4 ms late and then one on time are late frames.
    #[test]
    fn a_phase_shift_that_persists_is_a_restart() {
        let mut grid = Grid::default();
        for k in 0..6 {
            grid.frame(k * 100 * MS, 65_000, true);
        }
        for k in 6..12 {
            grid.frame(k * 100 * MS + 2_400_000, 65_000, true);
        }
        assert_eq!(grid.figures(), Some((65_000, 0)));

        let mut grid = Grid::default();
        let late = [0, 0, 0, 0, 0, 2_400_000, 2_400_000, 0, 0];
        for (k, &l) in late.iter().enumerate() {
            grid.frame(k as u64 * 100 * MS + l, 65_000, false);
        }
        assert_eq!(grid.figures(), Some((2_465_000, 0)));
    }

    /// A first period of 7.6 ms (a PDO sent at NMT start, before its SYNCs), then 10 ms: the
    /// grid's period is the 10 ms after the odd one, not 8 ms with 2 ms of lateness a frame.
    #[test]
    fn an_odd_first_period_does_not_set_the_grid() {
        let mut grid = Grid::default();
        grid.frame(0, 100_000, true);
        for k in 0..50 {
            grid.frame(7_600_000 + k * 10 * MS, 100_000, true);
        }
        assert_eq!(grid.figures(), Some((100_000, 0)));
    }

    #[test]
    fn idle_bus() {
        // 1 µs bits: intermission 3 µs, slack 2 µs.
        assert!(starts_on_idle_bus(200_000, 100_000, Some(94_000), 1_000));
        assert!(!starts_on_idle_bus(200_000, 100_000, Some(95_000), 1_000));
        assert!(starts_on_idle_bus(200_000, 100_000, None, 1_000));
    }
}
