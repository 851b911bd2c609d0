//! Streaming statistics in bounded memory: exact moments, histogram quantiles, decimated series.

use hdrhistogram::Histogram;
use serde::Serialize;

/// Significant figures of every histogram (0.1 % relative resolution).
const SIGFIG: u8 = 3;

/// Count, mean, standard deviation, min and max of a stream of values.
///
/// Sums are taken relative to the first value (no division per value, and no cancellation:
/// the shifted values are small wherever the spread is small).
#[derive(Debug, Clone, Default)]
pub struct Moments {
    count: u64,
    shift: i64,
    sum: f64,
    sum_sq: f64,
    min: i64,
    max: i64,
}

impl Moments {
    /// Adds one value.
    #[inline]
    pub fn add(&mut self, value: i64) {
        if self.count == 0 {
            self.shift = value;
            self.min = value;
            self.max = value;
        } else {
            self.min = self.min.min(value);
            self.max = self.max.max(value);
        }
        self.count += 1;
        let x = value.wrapping_sub(self.shift) as f64;
        self.sum += x;
        self.sum_sq += x * x;
    }

    /// Adds `count` copies of `value`.
    pub fn add_n(&mut self, value: i64, count: u64) {
        if count == 0 {
            return;
        }
        self.add(value);
        let rest = (count - 1) as f64;
        let x = value.wrapping_sub(self.shift) as f64;
        self.count += count - 1;
        self.sum += x * rest;
        self.sum_sq += x * x * rest;
    }

    /// Number of values.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Mean (0 when empty).
    pub fn mean(&self) -> f64 {
        if self.count == 0 {
            0.0
        } else {
            self.shift as f64 + self.sum / self.count as f64
        }
    }

    /// Population standard deviation (0 with fewer than two values).
    pub fn std(&self) -> f64 {
        if self.count < 2 {
            return 0.0;
        }
        let n = self.count as f64;
        let mean = self.sum / n;
        (self.sum_sq / n - mean * mean).max(0.0).sqrt()
    }

    /// Smallest value, if any.
    pub fn min(&self) -> Option<i64> {
        (self.count > 0).then_some(self.min)
    }

    /// Largest value, if any.
    pub fn max(&self) -> Option<i64> {
        (self.count > 0).then_some(self.max)
    }

    /// Figures of these values with the median and 99th percentile from `quantile`, shifted by
    /// `offset` (raw units) and scaled by `scale`; `None` when there are no values.
    fn summary(
        &self,
        quantile: impl Fn(f64) -> Option<i64>,
        offset: i64,
        scale: f64,
    ) -> Option<DistributionSummary> {
        let f = |v: i64| (v - offset) as f64 * scale;
        Some(DistributionSummary {
            count: self.count,
            mean: (self.mean() - offset as f64) * scale,
            std: self.std() * scale,
            min: f(self.min()?),
            p50: f(quantile(0.5)?),
            p99: f(quantile(0.99)?),
            max: f(self.max()?),
        })
    }
}

/// A distribution of non-negative integer values (nanoseconds, bits): exact moments plus an
/// auto-resizing HDR histogram (3 significant figures) for quantiles.
#[derive(Debug, Clone)]
pub struct Distribution {
    moments: Moments,
    histogram: Histogram<u64>,
}

impl Default for Distribution {
    fn default() -> Self {
        Self::new()
    }
}

impl Distribution {
    /// An empty distribution.
    pub fn new() -> Self {
        // SIGFIG is within hdrhistogram's 0..=5, so construction cannot fail.
        let histogram = Histogram::new(SIGFIG).unwrap_or_else(|_| unreachable!());
        Distribution {
            moments: Moments::default(),
            histogram,
        }
    }

    /// Adds one value (negative values are clamped to 0).
    #[inline]
    pub fn add(&mut self, value: i64) {
        let value = value.max(0);
        self.moments.add(value);
        // Auto-resize covers every u64, so recording cannot fail.
        let _ = self.histogram.record(value as u64);
    }

    /// Adds `count` copies of `value`.
    pub fn add_n(&mut self, value: i64, count: u64) {
        let value = value.max(0);
        self.moments.add_n(value, count);
        let _ = self.histogram.record_n(value as u64, count);
    }

    /// The exact moments.
    pub fn moments(&self) -> &Moments {
        &self.moments
    }

    /// Number of values.
    pub fn count(&self) -> u64 {
        self.moments.count
    }

    /// The value at quantile `q` (0..=1), within the histogram's resolution; exact at 0 and 1.
    pub fn quantile(&self, q: f64) -> Option<i64> {
        if self.moments.count == 0 {
            return None;
        }
        if q <= 0.0 {
            return self.moments.min();
        }
        if q >= 1.0 {
            return self.moments.max();
        }
        let value = self.histogram.value_at_quantile(q) as i64;
        // The histogram reports bucket edges; never beyond the exact extremes.
        Some(value.clamp(self.moments.min, self.moments.max))
    }

    /// The underlying histogram.
    pub fn histogram(&self) -> &Histogram<u64> {
        &self.histogram
    }

    /// Values recorded within `low..=high` (bucket resolution).
    pub fn count_between(&self, low: i64, high: i64) -> u64 {
        if high < 0 || high < low {
            return 0;
        }
        self.histogram.count_between(low.max(0) as u64, high as u64)
    }

    /// Summary figures, values scaled by `scale` (e.g. 1e-3 for ns → µs).
    pub fn summary(&self, scale: f64) -> Option<DistributionSummary> {
        self.moments.summary(|q| self.quantile(q), 0, scale)
    }

    /// Linear bins of `width` from 0 up to the maximum: `(low, high, count)` in raw units.
    pub fn bins(&self, width: u64) -> Vec<(u64, u64, u64)> {
        let width = width.max(1);
        let mut bins = Vec::new();
        if self.moments.count == 0 {
            return bins;
        }
        let mut low = 0;
        for v in self.histogram.iter_linear(width) {
            let high = v.value_iterated_to() + 1;
            if v.count_since_last_iteration() > 0 || !bins.is_empty() {
                bins.push((low, high, v.count_since_last_iteration()));
            }
            low = high;
        }
        bins
    }
}

/// A distribution of signed values: two histograms (non-negative values and magnitudes of
/// negative ones) so quantiles keep their relative resolution on both sides of zero.
#[derive(Debug, Clone, Default)]
pub struct SignedDistribution {
    moments: Moments,
    positive: Distribution,
    negative: Distribution,
}

impl SignedDistribution {
    /// Adds one value.
    pub fn add(&mut self, value: i64) {
        self.moments.add(value);
        if value >= 0 {
            self.positive.add(value);
        } else {
            self.negative.add(value.saturating_neg());
        }
    }

    /// The exact moments.
    pub fn moments(&self) -> &Moments {
        &self.moments
    }

    /// The value at quantile `q` (0..=1); exact at 0 and 1.
    pub fn quantile(&self, q: f64) -> Option<i64> {
        let total = self.moments.count;
        if total == 0 {
            return None;
        }
        if q <= 0.0 {
            return self.moments.min();
        }
        if q >= 1.0 {
            return self.moments.max();
        }
        let negatives = self.negative.count();
        let rank = q * total as f64;
        if rank < negatives as f64 {
            // The rank-th smallest value is among the negatives: the (negatives − rank)-th
            // largest magnitude.
            let q_neg = 1.0 - rank / negatives as f64;
            self.negative.quantile(q_neg).map(|m| -m)
        } else {
            let positives = total - negatives;
            let q_pos = (rank - negatives as f64) / positives as f64;
            self.positive.quantile(q_pos)
        }
    }

    /// Values recorded within `low..=high` (bucket resolution).
    pub fn count_between(&self, low: i64, high: i64) -> u64 {
        let positive = self.positive.count_between(low.max(0), high);
        let negative = if low < 0 {
            // Magnitudes of the negative values in range: −min(high, −1) ..= −low.
            let high_magnitude = low.saturating_neg();
            let low_magnitude = high.min(-1).saturating_neg();
            self.negative.count_between(low_magnitude, high_magnitude)
        } else {
            0
        };
        positive + negative
    }

    /// Summary figures shifted by `offset` (raw units) and scaled by `scale`.
    pub fn summary_shifted(&self, offset: i64, scale: f64) -> Option<DistributionSummary> {
        self.moments.summary(|q| self.quantile(q), offset, scale)
    }
}

/// A distribution of values that cluster around one value (periods): quantiles are taken on
/// the deviation from the first value, so their resolution follows the spread (a 10 ms period
/// with microseconds of jitter keeps microsecond quantiles), not the magnitude.
#[derive(Debug, Clone, Default)]
pub struct RelativeDistribution {
    reference: Option<i64>,
    moments: Moments,
    deviation: SignedDistribution,
}

impl RelativeDistribution {
    /// Adds one value.
    #[inline]
    pub fn add(&mut self, value: i64) {
        let reference = *self.reference.get_or_insert(value);
        self.moments.add(value);
        self.deviation.add(value - reference);
    }

    /// The exact moments.
    pub fn moments(&self) -> &Moments {
        &self.moments
    }

    /// Number of values.
    pub fn count(&self) -> u64 {
        self.moments.count()
    }

    /// The value at quantile `q` (0..=1); exact at 0 and 1.
    pub fn quantile(&self, q: f64) -> Option<i64> {
        Some(self.reference? + self.deviation.quantile(q)?)
    }

    /// Values recorded within `low..=high`.
    pub fn count_between(&self, low: i64, high: i64) -> u64 {
        self.reference
            .map_or(0, |r| self.deviation.count_between(low - r, high - r))
    }

    /// Summary figures scaled by `scale`.
    pub fn summary(&self, scale: f64) -> Option<DistributionSummary> {
        self.moments.summary(|q| self.quantile(q), 0, scale)
    }
}

/// Figures of a distribution, in the unit the field name of the containing report gives.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DistributionSummary {
    pub count: u64,
    pub mean: f64,
    pub std: f64,
    pub min: f64,
    pub p50: f64,
    pub p99: f64,
    pub max: f64,
}

/// A time series kept in bounded memory for plots: when full, adjacent pairs are merged, keeping
/// the point of larger magnitude, so spikes survive decimation.
#[derive(Debug, Clone)]
pub struct Decimator {
    capacity: usize,
    points: Vec<(f64, f64)>,
    /// Points folded into each kept point.
    stride: u64,
    /// The pending point of the current stride, and how many have been folded into it.
    pending: Option<((f64, f64), u64)>,
}

impl Decimator {
    /// A series of at most `capacity` (≥ 2) points.
    pub fn new(capacity: usize) -> Self {
        Decimator {
            capacity: capacity.max(2),
            points: Vec::new(),
            stride: 1,
            pending: None,
        }
    }

    /// Adds one point.
    pub fn push(&mut self, x: f64, y: f64) {
        let (point, folded) = match self.pending.take() {
            None => ((x, y), 1),
            Some((kept, n)) => (if y.abs() > kept.1.abs() { (x, y) } else { kept }, n + 1),
        };
        if folded < self.stride {
            self.pending = Some((point, folded));
            return;
        }
        self.points.push(point);
        if self.points.len() >= self.capacity {
            let merged = self
                .points
                .chunks(2)
                .map(|pair| match pair {
                    [a, b] => {
                        if b.1.abs() > a.1.abs() {
                            *b
                        } else {
                            *a
                        }
                    }
                    [a] => *a,
                    _ => unreachable!("chunks(2) yields one or two points"),
                })
                .collect();
            self.points = merged;
            self.stride *= 2;
        }
    }

    /// The kept points (plus the pending one).
    pub fn points(&self) -> Vec<(f64, f64)> {
        let mut points = self.points.clone();
        if let Some((point, _)) = self.pending {
            points.push(point);
        }
        points
    }
}

#[cfg(test)]
mod test {
    use super::*;

    #[test]
    fn moments_match_hand_computation() {
        let mut m = Moments::default();
        for v in [2, 4, 4, 4, 5, 5, 7, 9] {
            m.add(v);
        }
        assert_eq!(m.count(), 8);
        assert_eq!(m.mean(), 5.0);
        // The textbook example: population standard deviation 2.
        assert!((m.std() - 2.0).abs() < 1e-12);
        assert_eq!((m.min(), m.max()), (Some(2), Some(9)));
    }

    #[test]
    fn distribution_quantiles_within_resolution() {
        let mut d = Distribution::new();
        for v in 1..=1000 {
            d.add(v * 1000);
        }
        let p50 = d.quantile(0.5).unwrap();
        assert!((p50 - 500_000).abs() <= 500, "{p50}");
        let p99 = d.quantile(0.99).unwrap();
        assert!((p99 - 990_000).abs() <= 1000, "{p99}");
        assert_eq!(d.quantile(1.0), Some(1_000_000));
        assert_eq!(d.quantile(0.0), Some(1000));
    }

    #[test]
    fn add_n_equals_repeated_add() {
        let mut a = Distribution::new();
        let mut b = Distribution::new();
        a.add(3);
        b.add(3);
        for _ in 0..20 {
            a.add(10);
        }
        b.add_n(10, 20);
        assert_eq!(a.count(), b.count());
        assert!((a.moments().mean() - b.moments().mean()).abs() < 1e-9);
        assert!((a.moments().std() - b.moments().std()).abs() < 1e-9);
    }

    #[test]
    fn signed_quantiles() {
        let mut d = SignedDistribution::default();
        for v in -500..500 {
            d.add(v);
        }
        assert_eq!(d.quantile(0.0), Some(-500));
        assert_eq!(d.quantile(1.0), Some(499));
        let p25 = d.quantile(0.25).unwrap();
        assert!((p25 + 250).abs() <= 1, "{p25}");
        let p75 = d.quantile(0.75).unwrap();
        assert!((p75 - 250).abs() <= 1, "{p75}");
        let s = d.summary_shifted(-500, 1.0).unwrap();
        assert_eq!((s.min, s.max), (0.0, 999.0));
    }

    /// Periods of 10 ms ± a few µs: quantiles to the microsecond, where a plain 3-figure
    /// histogram of the values would be 4 µs coarse.
    #[test]
    fn relative_distribution_resolves_small_jitter() {
        let mut d = RelativeDistribution::default();
        for (i, jitter) in [0, 3, -2, 5, 1, -4, 2, 0, 7, -1].into_iter().enumerate() {
            d.add(10_000_000 + jitter * 1000 + i as i64);
        }
        // Sorted deviations: −3995, −1998, −991, 0, 7, 1004, 2006, 3001, 5003, 7008 ns.
        let p50 = d.quantile(0.5).unwrap();
        assert!((p50 - 10_000_007).abs() <= 2, "{p50}");
        assert_eq!(d.quantile(1.0), Some(10_007_008));
        assert_eq!(d.quantile(0.0), Some(9_996_005));
        assert_eq!(d.count_between(9_998_000, 10_002_000), 5);
    }

    #[test]
    fn decimator_keeps_spikes_and_bounds_memory() {
        let mut s = Decimator::new(64);
        for i in 0..10_000 {
            let y = if i == 7777 { 100.0 } else { 1.0 };
            s.push(i as f64, y);
        }
        let points = s.points();
        assert!(points.len() <= 65);
        assert!(points.iter().any(|&(x, y)| x == 7777.0 && y == 100.0));
        assert!(points.windows(2).all(|w| w[0].0 < w[1].0));
    }
}
