//! Frame bit lengths and bus load, counted the three ways of can-utils' `canbusload`.
//!
//! Bit lengths come from [`protocol::bits`]: classic frames as `canbusload` counts them
//! (no stuffing, worst-case stuffing, exact stuffing), CAN FD frames split into the bits at the
//! nominal and at the data bit rate. Error frames are reports of the local controller, not
//! frames on the wire, and carry no bits.
//!
//! The exact count of a classic data frame (every frame of a classic bus) keeps the serialised
//! header of each identifier ([`ClassicHeader`]), so that only data and CRC are stuffed per
//! frame.

use embedded_can::{ExtendedId, Id, StandardId};
use protocol::bits::{self, ClassicHeader, Stuffing};
use serde::Serialize;

use crate::parse::{CanFrame, FrameKind};
use crate::stats::{Decimator, Distribution, DistributionSummary};

/// Index of a stuffing mode in the `[_; 3]` arrays of this module.
pub const MODES: [Stuffing; 3] = Stuffing::ALL;

/// Bits of one frame in each stuffing mode, at the nominal and at the data bit rate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FrameBits {
    /// Bits at the nominal (arbitration) bit rate, per mode in [`MODES`] order.
    pub nominal: [u32; 3],
    /// Bits at the data bit rate (CAN FD with BRS only), per mode.
    pub data: [u32; 3],
}

/// The bits `frame` occupies on the wire, or `None` for an error frame.
pub fn frame_bits(frame: &CanFrame) -> Option<FrameBits> {
    BitCounter::new().bits(frame)
}

/// Counts frame bits; holds the unstuffed and worst-case lengths of classic data frames, which
/// depend only on the identifier format and the data length, as `protocol::bits` gives them.
#[derive(Debug, Clone)]
pub struct BitCounter {
    /// `[extended][len] = (none, worst case)`.
    classic: [[(u32, u32); 9]; 2],
}

impl Default for BitCounter {
    fn default() -> Self {
        Self::new()
    }
}

impl BitCounter {
    /// Tables from `protocol::bits`.
    pub fn new() -> Self {
        let mut classic = [[(0, 0); 9]; 2];
        let zeros = [0u8; 8];
        for (extended, table) in classic.iter_mut().enumerate() {
            let id = if extended == 1 {
                Id::Extended(ExtendedId::ZERO)
            } else {
                Id::Standard(StandardId::ZERO)
            };
            for (len, entry) in table.iter_mut().enumerate() {
                let data = &zeros[..len];
                *entry = (
                    bits::data_frame_bits(id, data, Stuffing::None),
                    bits::data_frame_bits(id, data, Stuffing::WorstCase),
                );
            }
        }
        BitCounter { classic }
    }

    /// The bits `frame` occupies on the wire, or `None` for an error frame.
    #[inline]
    pub fn bits(&self, frame: &CanFrame) -> Option<FrameBits> {
        self.bits_cached(frame, &mut None)
    }

    /// [`BitCounter::bits`] with the caller's [`ClassicHeader`] of the frame's identifier, which
    /// is replaced when the length changes (`cache` must only ever see one identifier).
    #[inline]
    pub fn bits_cached(
        &self,
        frame: &CanFrame,
        cache: &mut Option<ClassicHeader>,
    ) -> Option<FrameBits> {
        let mut out = FrameBits::default();
        match frame.kind {
            FrameKind::Error => return None,
            FrameKind::Data => {
                let data = frame.payload();
                let len = data.len().min(8);
                let (none, worst) = self.classic[usize::from(frame.extended)][len];
                let header = match cache {
                    // `len <= 8`.
                    Some(header) if usize::from(header.len()) == len => *header,
                    _ => *cache.insert(ClassicHeader::raw(
                        frame.id,
                        frame.extended,
                        false,
                        len as u8,
                    )),
                };
                out.nominal = [none, worst, header.exact_bits(data)];
            }
            FrameKind::Remote => {
                let id = to_id(frame)?;
                for (slot, mode) in out.nominal.iter_mut().zip(MODES) {
                    *slot = bits::remote_frame_bits(id, frame.len, mode);
                }
            }
            FrameKind::Fd => {
                let id = to_id(frame)?;
                let brs = frame.fd_flags & CanFrame::BRS != 0;
                for (i, mode) in MODES.into_iter().enumerate() {
                    let fd = bits::fd_frame_bits(id, brs, frame.payload(), mode);
                    out.nominal[i] = fd.nominal;
                    out.data[i] = fd.data;
                }
            }
        }
        Some(out)
    }
}

fn to_id(frame: &CanFrame) -> Option<Id> {
    if frame.extended {
        ExtendedId::new(frame.id).map(Id::Extended)
    } else {
        // A standard identifier is at most 0x7FF, so it fits u16.
        StandardId::new(frame.id as u16).map(Id::Standard)
    }
}

/// Bit rates that turn bits into bus time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Bitrates {
    /// Nominal (arbitration) bit rate in bit/s.
    pub nominal: u32,
    /// CAN FD data-phase bit rate in bit/s (frames with BRS).
    pub data: u32,
}

impl Bitrates {
    /// Bus time in nanoseconds of `nominal` + `data` bits.
    pub fn busy_ns(&self, nominal: u64, data: u64) -> f64 {
        let at = |bits: u64, rate: u32| {
            if rate == 0 {
                0.0
            } else {
                bits as f64 * 1e9 / f64::from(rate)
            }
        };
        at(nominal, self.nominal) + at(data, self.data)
    }
}

/// Bit totals per stuffing mode, split by bit rate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct BitTotals {
    pub nominal: [u64; 3],
    pub data: [u64; 3],
}

impl BitTotals {
    /// Adds one frame.
    #[inline]
    pub fn add(&mut self, bits: &FrameBits) {
        for i in 0..3 {
            self.nominal[i] += u64::from(bits.nominal[i]);
            self.data[i] += u64::from(bits.data[i]);
        }
    }

    /// Bus time in ns per mode.
    pub fn busy_ns(&self, rates: &Bitrates) -> [f64; 3] {
        core::array::from_fn(|i| rates.busy_ns(self.nominal[i], self.data[i]))
    }

    fn is_empty(&self) -> bool {
        self.nominal.iter().chain(&self.data).all(|&b| b == 0)
    }
}

/// Load figures of one interface in one stuffing mode.
#[derive(Debug, Clone, Serialize)]
pub struct ModeLoad {
    /// `none`, `worst-case` or `exact`.
    pub stuffing: &'static str,
    /// Bits counted in this mode.
    pub bits: u64,
    /// Bus time over the interface's time span (0..=1, more than 1 means the log is
    /// inconsistent with the bit rate).
    pub overall: Option<f64>,
    /// Load of each whole wall-clock second (fractions): the partial first and last seconds are
    /// left out; `None` without a whole second.
    pub per_second: Option<DistributionSummary>,
    /// Start of the busiest whole second, in s.
    pub peak_second_s: Option<f64>,
}

/// Streaming per-second bus load of one interface.
#[derive(Debug, Clone)]
pub struct LoadMeter {
    rates: Bitrates,
    totals: BitTotals,
    /// The second being filled (wall-clock second index) and its bits.
    current: Option<(u64, BitTotals)>,
    /// End of the open second, in ns.
    current_end_ns: u64,
    /// The first second seen (partial, never recorded).
    first_second: Option<u64>,
    /// Per-second load in parts per million, per mode.
    per_second: [Distribution; 3],
    peak: [(i64, u64); 3],
    series: Option<Decimator>,
}

const PPM: f64 = 1e6;

impl LoadMeter {
    /// A meter at the given bit rates; `series_points` > 0 keeps the exact-stuffing load per
    /// second as a decimated series for plots.
    pub fn new(rates: Bitrates, series_points: usize) -> Self {
        LoadMeter {
            rates,
            totals: BitTotals::default(),
            current: None,
            current_end_ns: 0,
            first_second: None,
            per_second: Default::default(),
            peak: [(-1, 0); 3],
            series: (series_points > 0).then(|| Decimator::new(series_points)),
        }
    }

    /// Accounts one frame at time `t_ns`.
    #[inline]
    pub fn add(&mut self, t_ns: u64, bits: &FrameBits) {
        self.totals.add(bits);
        if let Some((_, acc)) = &mut self.current {
            // Within the open second (or out of order before it): no division needed.
            if t_ns < self.current_end_ns {
                acc.add(bits);
                return;
            }
        }
        let second = t_ns / 1_000_000_000;
        self.close_until(second);
        let mut acc = BitTotals::default();
        acc.add(bits);
        self.current = Some((second, acc));
        self.current_end_ns = (second + 1).saturating_mul(1_000_000_000);
        self.first_second.get_or_insert(second);
    }

    /// Closes the open second and records the empty seconds up to `next` (exclusive).
    fn close_until(&mut self, next: u64) {
        let Some((second, acc)) = self.current.take() else {
            return;
        };
        if Some(second) != self.first_second {
            self.record(second, &acc);
        }
        let empty = next.saturating_sub(second + 1);
        if empty > 0 {
            for dist in &mut self.per_second {
                dist.add_n(0, empty);
            }
            for peak in &mut self.peak {
                if peak.0 < 0 {
                    *peak = (0, second + 1);
                }
            }
            if let Some(series) = &mut self.series {
                series.push((second + 1) as f64, 0.0);
                if empty > 1 {
                    series.push((next - 1) as f64, 0.0);
                }
            }
        }
    }

    fn record(&mut self, second: u64, acc: &BitTotals) {
        let busy = acc.busy_ns(&self.rates);
        for ((busy, dist), peak) in busy.iter().zip(&mut self.per_second).zip(&mut self.peak) {
            let ppm = (busy / 1e9 * PPM).round() as i64;
            dist.add(ppm);
            if ppm > peak.0 {
                *peak = (ppm, second);
            }
        }
        if let Some(series) = &mut self.series {
            series.push(second as f64, busy[2] / 1e9);
        }
    }

    /// Totals of every frame accounted.
    pub fn totals(&self) -> &BitTotals {
        &self.totals
    }

    /// Figures per mode, for an interface whose frames span `span_ns`.
    pub fn figures(&self, span_ns: u64) -> [ModeLoad; 3] {
        let busy = self.totals.busy_ns(&self.rates);
        core::array::from_fn(|i| {
            let dist = &self.per_second[i];
            ModeLoad {
                stuffing: MODES[i].name(),
                bits: self.totals.nominal[i] + self.totals.data[i],
                overall: (span_ns > 0 && !self.totals.is_empty()).then(|| busy[i] / span_ns as f64),
                per_second: dist.summary(1.0 / PPM),
                peak_second_s: (dist.count() > 0).then(|| self.peak[i].1 as f64),
            }
        })
    }

    /// The exact-stuffing load per second, as `(second, load)` points (if kept).
    pub fn series(&self) -> Vec<(f64, f64)> {
        self.series
            .as_ref()
            .map(Decimator::points)
            .unwrap_or_default()
    }
}

#[cfg(test)]
mod test {
    use super::*;
    use crate::parse::{Line, parse_line};

    fn bits_of(line: &str) -> Option<FrameBits> {
        match parse_line(line.as_bytes()) {
            Ok(Line::Frame(r)) => frame_bits(&r.frame),
            other => panic!("{other:?}"),
        }
    }

    // Hand-worked bit counts (canbusload's definitions; the 3-bit intermission included).
    //
    // 11-bit, no stuffing: SOF 1 + ID 11 + RTR 1 + IDE 1 + r0 1 + DLC 4 + 8n + CRC 15
    // + CRC delimiter 1 + ACK 1 + ACK delimiter 1 + EOF 7 + intermission 3 = 47 + 8n.
    // Worst case (canframelen.h): 55 + 10n (11-bit), 80 + 10n (29-bit).
    //
    // Exact, `000#` (ID 0, no data): the stuffed region SOF..CRC is 34 bits. SOF, ID, RTR,
    // IDE, r0 and DLC are 19 zeros; the CRC register of an all-zero message stays 0, so the CRC
    // adds 15 more zeros. After five equal bits a stuff bit of the opposite value (here 1) is
    // inserted and the next data bit starts a new run, so a stuff bit follows data bits 5, 10,
    // 15, 20, 25 and 30: 6 stuff bits, 47 + 6 = 53.
    //
    // Exact, `7FF#` (ID 0x7FF, no data): SOF 0, eleven 1s, RTR/IDE/r0 and DLC = seven 0s, then
    // the CRC-15 (polynomial 0x4599) of those 19 bits, 0x272F = 010 0111 0010 1111 (computed
    // separately with a bitwise CRC). Bits 2..6 are five 1s → stuff 0; bits 7..11 five more →
    // stuff 0; bit 12 is the last 1; bits 13..17 are five 0s → stuff 1; bits 18, 19 and the
    // CRC's leading 0 make a run of three; the CRC has no run longer than four. 3 stuff bits:
    // 47 + 3 = 50.
    //
    // Exact, SYNC `080#01`: SOF 0 | ID 000 1000 0000 | RTR, IDE, r0 000 | DLC 0001 | data
    // 0000 0001 | CRC 0x0601 = 000 0110 0000 0001. Runs of zeros: bits 6..18 (13 zeros) → stuff
    // after bits 10 and 15; data bits 20..26 (7 zeros) → stuff after bit 24; CRC bits 34..41
    // (8 zeros) → stuff after bit 38. 4 stuff bits: 47 + 8 + 4 = 59.
    #[test]
    fn hand_worked_bit_counts() {
        let b = bits_of("(1.000000) can0 000#").unwrap();
        assert_eq!(b.nominal, [47, 55, 53]);
        assert_eq!(b.data, [0, 0, 0]);

        let b = bits_of("(1.000000) can0 7FF#").unwrap();
        assert_eq!(b.nominal, [47, 55, 50]);

        // SYNC with counter 1: 8 data bits. None: 47 + 8 = 55; worst: 55 + 10 = 65.
        let b = bits_of("(1.000000) can0 080#01").unwrap();
        assert_eq!(b.nominal, [55, 65, 59]);

        // 8 bytes: 47 + 64 = 111; worst 55 + 80 = 135. 29-bit: 67 + 64 = 131; 80 + 80 = 160.
        let b = bits_of("(1.000000) can0 181#0102030405060708").unwrap();
        assert_eq!(b.nominal[..2], [111, 135]);
        let b = bits_of("(1.000000) can0 12345678#0102030405060708").unwrap();
        assert_eq!(b.nominal[..2], [131, 160]);

        // A remote frame asking for 4 bytes carries no data field: 47 bits unstuffed.
        let b = bits_of("(1.000000) can0 123#R4").unwrap();
        assert_eq!(b.nominal[0], 47);

        // Error frames are not on the wire.
        assert_eq!(bits_of("(1.000000) can0 20000004#000C000000000000"), None);
    }

    proptest::proptest! {
        #[test]
        fn unstuffed_and_worst_case_depend_on_format_and_length_only(
            id in 0u32..0x2000_0000,
            extended in proptest::bool::ANY,
            data in proptest::collection::vec(proptest::num::u8::ANY, 0..=8),
        ) {
            let counter = BitCounter::new();
            let frame_id = if extended {
                Id::Extended(ExtendedId::new(id).unwrap())
            } else {
                Id::Standard(StandardId::new((id & 0x7FF) as u16).unwrap())
            };
            let (none, worst) = counter.classic[usize::from(extended)][data.len()];
            proptest::prop_assert_eq!(none, bits::data_frame_bits(frame_id, &data, Stuffing::None));
            proptest::prop_assert_eq!(
                worst,
                bits::data_frame_bits(frame_id, &data, Stuffing::WorstCase)
            );
        }
    }

    #[test]
    fn fd_bits_split_by_rate() {
        // FD, 11-bit, 8 bytes, no BRS, no stuffing: arbitration 17 + ESI 1 + DLC 4 + 64
        // + stuff count 4 + CRC-17 + 6 fixed stuff bits + CRC del 1 + ACK 2 + EOF 7 + IFS 3.
        let b = bits_of("(1.000000) can1 123##00102030405060708").unwrap();
        assert_eq!(b.nominal[0], 17 + 1 + 4 + 64 + 4 + 17 + 6 + 1 + 2 + 7 + 3);
        assert_eq!(b.data[0], 0);
        // With BRS, ESI..CRC delimiter move to the data rate.
        let b = bits_of("(1.000000) can1 123##10102030405060708").unwrap();
        assert_eq!(b.data[0], 1 + 4 + 64 + 4 + 17 + 6 + 1);
        assert_eq!(b.nominal[0], 17 + 2 + 7 + 3);
    }

    #[test]
    fn per_second_load_skips_partial_seconds() {
        let rates = Bitrates {
            nominal: 1_000_000,
            data: 1_000_000,
        };
        let mut meter = LoadMeter::new(rates, 16);
        let frame = FrameBits {
            nominal: [100, 100, 100],
            data: [0; 3],
        };
        // Second 10 (partial, first), 11: 1000 frames, 12: nothing, 13: 500 frames, 14: one (last).
        meter.add(10_500_000_000, &frame);
        for i in 0..1000 {
            meter.add(11_000_000_000 + i * 1_000_000, &frame);
        }
        for i in 0..500 {
            meter.add(13_000_000_000 + i * 1_000_000, &frame);
        }
        meter.add(14_100_000_000, &frame);
        let figures = meter.figures(14_100_000_000 - 10_500_000_000);
        let exact = &figures[2];
        // 1000 frames × 100 bits at 1 Mbit/s = 0.1 s of bus time in second 11.
        let per_second = exact.per_second.unwrap();
        assert_eq!(per_second.count, 3);
        assert!((per_second.max - 0.1).abs() < 1e-9);
        assert!((per_second.min - 0.0).abs() < 1e-9);
        assert!((per_second.mean - 0.05).abs() < 1e-9);
        assert_eq!(exact.peak_second_s, Some(11.0));
        // Overall: 1502 frames × 100 µs over 3.6 s.
        let overall = exact.overall.unwrap();
        assert!((overall - 1502.0 * 100e-6 / 3.6).abs() < 1e-9, "{overall}");
        assert_eq!(exact.bits, 150_200);
    }
}
