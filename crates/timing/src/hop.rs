//! The latency a CAN gateway adds between two interfaces, from one candump log of both.
//!
//! Nodes on separate hosts (or network namespaces) joined by the kernel's CAN gateway
//! (`cangw`) see each other's frames one hop later. A log that records both sides — `candump
//! -L any` on the gateway host names the interface on every line — shows each forwarded frame
//! twice: on the side it was sent on, then on the other. [`HopAnalyzer`] pairs them: a frame
//! on one side is the forwarded copy of the oldest frame with the same identifier and payload
//! still waiting on the other side, if that one is at most [`HopConfig::max_hop_ns`] older; a
//! frame with no such partner is a source frame, waiting for its copy. A gateway forwards the
//! frames of one identifier in order, so pairing oldest first matches a payload sent twice to
//! its copies in turn, and frames of other identifiers in between change nothing.
//!
//! Reported per direction and per CANopen message class (by function code): frames forwarded,
//! the hop latency p50/p99/max, and source frames never forwarded (lost, filtered out by the
//! gateway, or copied later than the window).
//!
//! The module owns the pairing and the report; it never reads a clock or a file (the caller
//! feeds lines or records, in log order).

use std::collections::{HashMap, VecDeque};

use serde::Serialize;

use crate::parse::{self, Iface, Parsed, Record, TimeKind};
use crate::stats::Distribution;

/// What the pairing needs to know.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HopConfig {
    /// The longest hop taken as a forward, ns; an older waiting frame counts as not forwarded.
    pub max_hop_ns: u64,
}

impl Default for HopConfig {
    /// A hop of at most 100 ms.
    fn default() -> Self {
        HopConfig {
            max_hop_ns: 100_000_000,
        }
    }
}

/// The CANopen message class of a standard identifier (by its function code, CiA 301's
/// predefined connection set); extended frames are `extended`.
pub fn class_name(id: u32, extended: bool) -> &'static str {
    if extended {
        return "extended";
    }
    match id {
        0x000 => "NMT",
        0x080 => "SYNC",
        0x081..=0x0FF => "EMCY/SYNC",
        0x100 => "TIME",
        0x180..=0x1FF => "TPDO1",
        0x200..=0x27F => "RPDO1",
        0x280..=0x2FF => "TPDO2",
        0x300..=0x37F => "RPDO2",
        0x380..=0x3FF => "TPDO3",
        0x400..=0x47F => "RPDO3",
        0x480..=0x4FF => "TPDO4",
        0x500..=0x57F => "RPDO4",
        0x580..=0x5FF => "SDO tx",
        0x600..=0x67F => "SDO rx",
        0x700..=0x77F => "heartbeat",
        _ => "other",
    }
}

/// Frames and hop latencies of one direction (or one class of it).
#[derive(Debug, Clone, Default)]
struct Tally {
    latency: Distribution,
    not_forwarded: u64,
}

impl Tally {
    fn summary(&self) -> HopFigures {
        let us = |q: f64| self.latency.quantile(q).map(|ns| ns as f64 / 1e3);
        HopFigures {
            forwarded: self.latency.count(),
            not_forwarded: self.not_forwarded,
            p50_us: us(0.5),
            p99_us: us(0.99),
            max_us: us(1.0),
        }
    }
}

/// A frame waiting on one side for its copy on the other.
#[derive(Debug, Clone, Copy)]
struct Waiting {
    time_ns: u64,
    class: &'static str,
}

/// Frames waiting on one side, by identifier key and payload, oldest first.
type WaitingFrames = HashMap<(u32, Vec<u8>), VecDeque<Waiting>>;

/// Pairs the frames of a log of both sides of a gateway.
#[derive(Debug)]
pub struct HopAnalyzer {
    sides: [Iface; 2],
    config: HopConfig,
    /// Per side, the frames sent there and not yet seen on the other side, by identifier key
    /// and payload, oldest first.
    waiting: [WaitingFrames; 2],
    /// Per direction (0: from side 0 to side 1), all classes and each class.
    totals: [Tally; 2],
    classes: [HashMap<&'static str, Tally>; 2],
    /// Lines that were not frames of either side, and lines that did not parse.
    other_lines: u64,
    malformed: u64,
    untimed: u64,
}

impl HopAnalyzer {
    /// A pairing of the frames on `a` and `b`.
    pub fn new(a: Iface, b: Iface, config: HopConfig) -> HopAnalyzer {
        HopAnalyzer {
            sides: [a, b],
            config,
            waiting: Default::default(),
            totals: Default::default(),
            classes: Default::default(),
            other_lines: 0,
            malformed: 0,
            untimed: 0,
        }
    }

    /// Feed one candump line (without its newline); lines that are not frames are counted.
    pub fn push_line(&mut self, line: &[u8]) {
        let mut record = Record::default();
        match parse::parse_into(line, &mut record) {
            Ok(Parsed::Frame) => self.push_record(&record),
            Ok(_) => self.other_lines += 1,
            Err(_) => self.malformed += 1,
        }
    }

    /// Feed one frame, in log order.
    pub fn push_record(&mut self, record: &Record) {
        let Some(side) = self.sides.iter().position(|&s| s == record.iface) else {
            self.other_lines += 1;
            return;
        };
        if record.time_kind != TimeKind::Absolute {
            // A hop is a difference of two lines' times: relative stamps do not give it.
            self.untimed += 1;
            return;
        }
        let other = 1 - side;
        let t = record.time_ns;
        let key = (record.frame.key(), record.frame.payload().to_vec());
        let class = class_name(record.frame.id, record.frame.extended);
        // The copy of the oldest frame of the other side with this identifier and payload
        // within the window; waiting frames older than the window were not forwarded.
        if let Some(queue) = self.waiting[other].get_mut(&key) {
            while let Some(front) = queue.front().copied() {
                if t.saturating_sub(front.time_ns) <= self.config.max_hop_ns {
                    break;
                }
                queue.pop_front();
                Self::lost(
                    &mut self.totals[other],
                    &mut self.classes[other],
                    front.class,
                );
            }
            if let Some(source) = queue.pop_front() {
                let hop_ns = t.saturating_sub(source.time_ns);
                let hop = i64::try_from(hop_ns).unwrap_or(i64::MAX);
                self.totals[other].latency.add(hop);
                self.classes[other]
                    .entry(source.class)
                    .or_default()
                    .latency
                    .add(hop);
                return;
            }
        }
        self.waiting[side]
            .entry(key)
            .or_default()
            .push_back(Waiting { time_ns: t, class });
    }

    fn lost(total: &mut Tally, classes: &mut HashMap<&'static str, Tally>, class: &'static str) {
        total.not_forwarded += 1;
        classes.entry(class).or_default().not_forwarded += 1;
    }

    /// The report: every frame still waiting counts as not forwarded.
    pub fn finish(mut self) -> HopReport {
        for side in 0..2 {
            let waiting = std::mem::take(&mut self.waiting[side]);
            for w in waiting.into_values().flatten() {
                Self::lost(&mut self.totals[side], &mut self.classes[side], w.class);
            }
        }
        let directions = (0..2)
            .map(|from| {
                let mut classes: Vec<HopClass> = self.classes[from]
                    .iter()
                    .map(|(&class, tally)| HopClass {
                        class,
                        figures: tally.summary(),
                    })
                    .collect();
                classes.sort_by(|a, b| a.class.cmp(b.class));
                HopDirection {
                    from: self.sides[from].to_string_lossy(),
                    to: self.sides[1 - from].to_string_lossy(),
                    figures: self.totals[from].summary(),
                    classes,
                }
            })
            .collect();
        HopReport {
            max_hop_us: self.config.max_hop_ns as f64 / 1e3,
            directions,
            other_lines: self.other_lines,
            malformed: self.malformed,
            untimed: self.untimed,
        }
    }
}

/// Forwarded and lost frames of a direction or class, and the hop latency.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct HopFigures {
    /// Frames seen on both sides.
    pub forwarded: u64,
    /// Frames seen on the sending side only.
    pub not_forwarded: u64,
    /// Hop latency quantiles, µs (`None` without a forwarded frame); p50 and p99 within three
    /// significant figures, the maximum exact.
    pub p50_us: Option<f64>,
    pub p99_us: Option<f64>,
    pub max_us: Option<f64>,
}

/// One message class of a direction.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HopClass {
    pub class: &'static str,
    #[serde(flatten)]
    pub figures: HopFigures,
}

/// One direction through the gateway.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HopDirection {
    /// The interface the frames were sent on.
    pub from: String,
    /// The interface they were forwarded to.
    pub to: String,
    #[serde(flatten)]
    pub figures: HopFigures,
    /// Per class, sorted by name.
    pub classes: Vec<HopClass>,
}

/// The hop report of a log.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HopReport {
    /// The pairing window, µs.
    pub max_hop_us: f64,
    /// Both directions, the first from the first interface named.
    pub directions: Vec<HopDirection>,
    /// Lines that were no frame of either interface (other interfaces, comments).
    pub other_lines: u64,
    /// Lines that did not parse.
    pub malformed: u64,
    /// Frames of the two interfaces without an absolute timestamp (not paired).
    pub untimed: u64,
}

impl HopReport {
    /// The report as text, a table per direction.
    pub fn to_text(&self) -> String {
        use std::fmt::Write as _;
        let mut out = String::new();
        let us = |v: Option<f64>| v.map_or("-".to_owned(), |v| format!("{v:.1}"));
        for d in &self.directions {
            let _ = writeln!(
                out,
                "Hop {} → {}: {} forwarded, {} not forwarded (window {:.0} µs)",
                d.from, d.to, d.figures.forwarded, d.figures.not_forwarded, self.max_hop_us
            );
            let _ = writeln!(
                out,
                "  {:<10} {:>9} {:>9} {:>9} {:>9} {:>9}",
                "class", "forwarded", "lost", "p50 µs", "p99 µs", "max µs"
            );
            let rows = d
                .classes
                .iter()
                .map(|c| (c.class, &c.figures))
                .chain(std::iter::once(("all", &d.figures)));
            for (class, f) in rows {
                let _ = writeln!(
                    out,
                    "  {:<10} {:>9} {:>9} {:>9} {:>9} {:>9}",
                    class,
                    f.forwarded,
                    f.not_forwarded,
                    us(f.p50_us),
                    us(f.p99_us),
                    us(f.max_us)
                );
            }
        }
        if self.other_lines + self.malformed + self.untimed > 0 {
            let _ = writeln!(
                out,
                "Lines of other interfaces or no frame: {}, malformed: {}, frames without an absolute time: {}",
                self.other_lines, self.malformed, self.untimed
            );
        }
        out
    }
}

#[cfg(test)]
mod test {
    use super::*;

    fn report(log: &str, window_ns: u64) -> HopReport {
        let mut hop = HopAnalyzer::new(
            Iface::new(b"vcan0").unwrap(),
            Iface::new(b"vxcan1").unwrap(),
            HopConfig {
                max_hop_ns: window_ns,
            },
        );
        for line in log.lines() {
            hop.push_line(line.as_bytes());
        }
        hop.finish()
    }

    fn class<'a>(d: &'a HopDirection, name: &str) -> &'a HopFigures {
        &d.classes.iter().find(|c| c.class == name).unwrap().figures
    }

    /// Both directions: SYNC and a TPDO forwarded vcan0 → vxcan1 (hops 20 and 35 µs), a
    /// command vxcan1 → vcan0 (50 µs); a frame of another interface is counted apart.
    #[test]
    fn pairs_each_frame_with_its_copy_per_direction() {
        let log = "\
(1700000000.000000) vcan0 080#
(1700000000.000020) vxcan1 080#
(1700000000.000100) vcan0 182#11223344
(1700000000.000120) vcan1 123#00
(1700000000.000135) vxcan1 182#11223344
(1700000000.000500) vxcan1 201#0F00
(1700000000.000550) vcan0 201#0F00
";
        let r = report(log, 1_000_000);
        let [there, back] = &r.directions[..] else {
            panic!("two directions: {r:?}")
        };
        assert_eq!(
            (there.from.as_str(), there.to.as_str()),
            ("vcan0", "vxcan1")
        );
        assert_eq!(there.figures.forwarded, 2);
        assert_eq!(there.figures.not_forwarded, 0);
        assert_eq!(there.figures.max_us, Some(35.0));
        assert_eq!(class(there, "SYNC").max_us, Some(20.0));
        assert_eq!(class(there, "TPDO1").p50_us, Some(35.0));
        assert_eq!(back.figures.forwarded, 1);
        assert_eq!(class(back, "RPDO1").max_us, Some(50.0));
        assert_eq!(r.other_lines, 1);
        assert!(
            r.to_text()
                .contains("Hop vcan0 → vxcan1: 2 forwarded, 0 not forwarded")
        );
    }

    /// A dropped frame, then the same payload again: the copy belongs to the second (the
    /// first is older than the 1 ms window), so the hop is 10 µs, not 2 ms, and the first
    /// counts as not forwarded; a frame never copied counts too.
    #[test]
    fn a_dropped_frame_is_not_forwarded() {
        let log = "\
(1700000000.000000) vcan0 182#01
(1700000000.002000) vcan0 182#01
(1700000000.002010) vxcan1 182#01
(1700000000.003000) vcan0 701#05
";
        let r = report(log, 1_000_000);
        let there = &r.directions[0];
        assert_eq!(there.figures.forwarded, 1);
        assert_eq!(there.figures.max_us, Some(10.0));
        assert_eq!(there.figures.not_forwarded, 2);
        assert_eq!(class(there, "TPDO1").not_forwarded, 1);
        assert_eq!(class(there, "heartbeat").not_forwarded, 1);
        assert_eq!(
            r.directions[1].figures,
            HopFigures {
                forwarded: 0,
                not_forwarded: 0,
                p50_us: None,
                p99_us: None,
                max_us: None,
            }
        );
    }

    /// The same payload twice in a row is paired in order (hops 30 and 25 µs, not 30 and
    /// 5); a copy of another identifier in between, out of the sources' order, is paired on
    /// its own (15 µs).
    #[test]
    fn the_same_payload_twice_and_reordered_identifiers() {
        let log = "\
(1700000000.000000) vcan0 181#AA
(1700000000.000010) vcan0 182#BB
(1700000000.000020) vcan0 181#AA
(1700000000.000025) vxcan1 182#BB
(1700000000.000030) vxcan1 181#AA
(1700000000.000045) vxcan1 181#AA
";
        let r = report(log, 1_000_000);
        let there = &r.directions[0];
        assert_eq!(there.figures.forwarded, 3);
        assert_eq!(there.figures.not_forwarded, 0);
        assert_eq!(class(there, "TPDO1").max_us, Some(30.0));
        // p50 within the histogram's three significant figures.
        let p50 = class(there, "TPDO1").p50_us.unwrap();
        assert!((p50 - 25.0).abs() < 0.05, "{p50}");
        assert_eq!(r.directions[1].figures.forwarded, 0);
    }
}
