//! Incremental-encoder counting: true coordinate in SI units → position value in counts.
//!
//! Counts are relative to the coordinate at power-on, quantised by floor to the count grid,
//! shifted by the preset and by scripted count jumps, and — for a rotary encoder — wrapped to
//! the total measuring range `0..range` (CiA 406 position value, UNSIGNED32). A linear
//! encoder's position value is INTEGER32 and saturates at its range.

use std::f64::consts::TAU;

use protocol::cia406::{LinearPosition, RotaryPosition};

/// Slack of the floor: a coordinate within 10⁻⁹ counts below a grid line counts as on it, so
/// exact multiples of the step (0.1 m at 10 µm/count) give the exact count despite rounding.
const GRID_SLACK: f64 = 1e-9;

/// The measuring scale of an encoder.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Scale {
    /// A linear encoder: one count per `step_m` metres.
    Linear {
        /// Measuring step, in m per count (10 µm by default).
        step_m: f64,
    },
    /// A rotary encoder.
    Rotary {
        /// Counts per revolution (0x6001).
        counts_per_rev: u32,
        /// Total measuring range in counts (0x6002): the position value wraps to `0..range`.
        total_range: u32,
    },
}

impl Scale {
    /// Counts per SI unit (per metre or per radian).
    pub fn counts_per_unit(&self) -> f64 {
        match *self {
            Scale::Linear { step_m } => 1.0 / step_m,
            Scale::Rotary { counts_per_rev, .. } => f64::from(counts_per_rev) / TAU,
        }
    }

    /// True for a rotary encoder.
    pub fn is_rotary(&self) -> bool {
        matches!(self, Scale::Rotary { .. })
    }

    /// Put a count into the position value's range: `0..range` for a rotary encoder
    /// ([`RotaryPosition::wrapped`]), the INTEGER32 bit pattern for a linear one, which
    /// saturates at the i32 range ([`LinearPosition::saturating`]).
    pub fn wrap(&self, counts: i64) -> u32 {
        match *self {
            Scale::Linear { .. } => LinearPosition::saturating(counts).0 as u32,
            Scale::Rotary { total_range, .. } => RotaryPosition::wrapped(counts, total_range).0,
        }
    }
}

/// The counting state of one encoder.
#[derive(Debug, Clone, PartialEq)]
pub struct Counter {
    scale: Scale,
    /// How the encoder is mounted: +1 counts up as the coordinate rises, −1 down.
    direction: f64,
    /// Count direction reversed (0x6000 bit 0, "code sequence"), on top of the mounting.
    reversed: bool,
    /// The true coordinate at power-on (the first sample), SI units.
    origin: Option<f64>,
    /// Counts added to the raw count: preset and jumps.
    offset: i64,
}

impl Counter {
    /// A counter that has not seen its power-on coordinate yet, counting up as the coordinate
    /// rises.
    pub fn new(scale: Scale) -> Counter {
        Counter {
            scale,
            direction: 1.0,
            reversed: false,
            origin: None,
            offset: 0,
        }
    }

    /// The same counter mounted the other way round when `direction` is negative.
    pub fn mounted(mut self, direction: f64) -> Counter {
        self.direction = if direction < 0.0 { -1.0 } else { 1.0 };
        self
    }

    /// Return the scale.
    pub fn scale(&self) -> Scale {
        self.scale
    }

    /// Change the scale (a new total measuring range); counts keep their meaning.
    pub fn set_scale(&mut self, scale: Scale) {
        self.scale = scale;
    }

    /// Return true once the power-on coordinate is known.
    pub fn has_origin(&self) -> bool {
        self.origin.is_some()
    }

    /// Take `coordinate` as the power-on position if none is known yet.
    pub fn power_on(&mut self, coordinate: f64) {
        if self.origin.is_none() && coordinate.is_finite() {
            self.origin = Some(coordinate);
        }
    }

    /// Forget preset and jumps and count from `coordinate` again (reset node).
    pub fn restart(&mut self, coordinate: Option<f64>) {
        self.origin = coordinate.filter(|c| c.is_finite());
        self.offset = 0;
    }

    /// Reverse the count direction (0x6000 bit 0).
    pub fn set_reversed(&mut self, reversed: bool) {
        self.reversed = reversed;
    }

    /// The raw count of `coordinate` with `noise_counts` added before quantisation.
    ///
    /// Non-finite inputs count as no displacement; counts saturate at ±2⁶²; before power-on
    /// the count is 0.
    pub fn raw_counts(&self, coordinate: f64, noise_counts: f64) -> i64 {
        let Some(origin) = self.origin else { return 0 };
        let sign = if self.reversed {
            -self.direction
        } else {
            self.direction
        };
        let continuous = sign * (coordinate - origin) * self.scale.counts_per_unit() + noise_counts;
        if !continuous.is_finite() {
            return 0;
        }
        const LIMIT: f64 = (1u64 << 62) as f64;
        (continuous + GRID_SLACK).floor().clamp(-LIMIT, LIMIT) as i64
    }

    /// The position value (wire bits) for a raw count.
    pub fn position_value(&self, raw_counts: i64) -> u32 {
        self.scale.wrap(raw_counts.saturating_add(self.offset))
    }

    /// Make the present position read `preset` (0x6003): `raw_counts` is the present raw count.
    ///
    /// `preset` is the position value's bit pattern: INTEGER32 for linear, UNSIGNED32 rotary.
    pub fn preset(&mut self, raw_counts: i64, preset: u32) {
        let wanted = if self.scale.is_rotary() {
            i64::from(preset)
        } else {
            i64::from(preset as i32)
        };
        self.offset = wanted - raw_counts;
    }

    /// Add a count jump (lost or spurious counts).
    pub fn jump(&mut self, counts: i64) {
        self.offset = self.offset.saturating_add(counts);
    }
}

#[cfg(test)]
mod test {
    use super::*;

    const LINEAR: Scale = Scale::Linear { step_m: 10e-6 };
    const ROTARY: Scale = Scale::Rotary {
        counts_per_rev: 4096,
        total_range: 4096,
    };

    fn counter(scale: Scale, origin: f64) -> Counter {
        let mut c = Counter::new(scale);
        c.power_on(origin);
        c
    }

    #[test]
    fn linear_floor_quantisation() {
        let c = counter(LINEAR, 0.0);
        for (x, counts) in [
            (0.0, 0),
            (9.999e-6, 0),
            (10e-6, 1),
            (0.1, 10_000),
            (0.123_456_7, 12_345),
            (-1e-9, -1),
            (-10e-6, -1),
            (-10.001e-6, -2),
            (-0.1, -10_000),
        ] {
            assert_eq!(c.raw_counts(x, 0.0), counts, "x = {x}");
        }
        assert_eq!(c.position_value(-1), 0xFFFF_FFFF);
        assert_eq!(c.position_value(-1) as i32, -1);
    }

    #[test]
    fn counts_are_relative_to_power_on() {
        let mut c = counter(LINEAR, 0.2);
        assert_eq!(c.raw_counts(0.2, 0.0), 0);
        assert_eq!(c.raw_counts(0.25, 0.0), 5_000);
        // A later power-on coordinate does not move the origin.
        c.power_on(0.3);
        assert_eq!(c.raw_counts(0.2, 0.0), 0);
        assert_eq!(Counter::new(LINEAR).raw_counts(0.5, 0.0), 0);
    }

    #[test]
    fn rotary_quantisation_and_wrap_around() {
        let c = counter(ROTARY, 0.0);
        let count = TAU / 4096.0;
        assert_eq!(c.raw_counts(0.5 * count, 0.0), 0);
        assert_eq!(c.raw_counts(1.0 * count, 0.0), 1);
        assert_eq!(c.raw_counts(std::f64::consts::PI, 0.0), 2048);
        assert_eq!(c.raw_counts(-0.5 * count, 0.0), -1);
        // -1 count wraps to the top of the range, a whole turn back to 0.
        assert_eq!(c.position_value(-1), 4095);
        assert_eq!(c.position_value(4096), 0);
        assert_eq!(c.position_value(4096 * 3 + 17), 17);
        assert_eq!(c.position_value(-4096 * 2 - 1), 4095);
        // Multi-turn range.
        let multi = Scale::Rotary {
            counts_per_rev: 4096,
            total_range: 4096 * 16,
        };
        assert_eq!(multi.wrap(4096 * 17), 4096);
        assert_eq!(multi.wrap(-1), 65_535);
    }

    #[test]
    fn preset_sets_the_present_value() {
        let mut c = counter(ROTARY, 0.0);
        // Power-on hanging down reads 0; preset it to half a turn.
        c.preset(0, 2048);
        assert_eq!(c.position_value(c.raw_counts(0.0, 0.0)), 2048);
        let up = c.raw_counts(std::f64::consts::PI, 0.0);
        assert_eq!(c.position_value(up), 0);
        let mut l = counter(LINEAR, 0.0);
        let raw = l.raw_counts(0.01, 0.0);
        l.preset(raw, (-500i32) as u32);
        assert_eq!(l.position_value(raw) as i32, -500);
        assert_eq!(l.position_value(l.raw_counts(0.0, 0.0)) as i32, -1_500);
    }

    #[test]
    fn jumps_accumulate_and_restart_clears() {
        let mut c = counter(LINEAR, 0.0);
        c.jump(100);
        c.jump(-30);
        assert_eq!(c.position_value(0), 70);
        c.restart(Some(0.5));
        assert_eq!(c.position_value(c.raw_counts(0.5, 0.0)), 0);
    }

    #[test]
    fn mounting_direction_and_code_sequence_combine() {
        let mut c = Counter::new(LINEAR).mounted(-1.0);
        c.power_on(0.0);
        assert_eq!(c.raw_counts(0.001, 0.0), -100);
        assert_eq!(c.raw_counts(-0.001, 0.0), 100);
        // The code-sequence bit reverses the reversed mounting: counts rise again.
        c.set_reversed(true);
        assert_eq!(c.raw_counts(0.001, 0.0), 100);
        let upright = counter(LINEAR, 0.0).mounted(1.0);
        assert_eq!(upright.raw_counts(0.001, 0.0), 100);
    }

    #[test]
    fn reversed_direction_and_bad_input() {
        let mut c = counter(LINEAR, 0.0);
        c.set_reversed(true);
        assert_eq!(c.raw_counts(0.001, 0.0), -100);
        assert_eq!(c.raw_counts(f64::NAN, 0.0), 0);
        assert_eq!(c.raw_counts(f64::INFINITY, 0.0), 0);
        assert_eq!(c.raw_counts(1e300, 0.0), -(1 << 62));
        let mut fresh = Counter::new(LINEAR);
        fresh.power_on(f64::NAN);
        assert!(!fresh.has_origin());
    }
}
