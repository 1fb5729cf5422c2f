//! Small numeric vocabulary every crate shares: the angle wrap, the heading distance and the
//! seeded generator.

use std::f64::consts::{PI, TAU};

/// `a` wrapped into `(-pi, pi]`: the one angle wrap of every crate. Exact for angles already in
/// range (they come back unchanged, bit for bit); otherwise the nearest multiple of `2 pi` is
/// taken off. NaN stays NaN.
#[must_use]
pub fn wrap_angle(a: f64) -> f64 {
    let w = a - TAU * (a / TAU).round();
    if w <= -PI { w + TAU } else { w }
}

/// `|a - b|` wrapped into `[0, period / 2]`: the distance between two headings of a shape that
/// looks the same every `period` (`2 pi` for any box, `pi` for a rectangle's outline, `pi / 2`
/// for a square's).
#[must_use]
pub fn angle_error(a_rad: f64, b_rad: f64, period: f64) -> f64 {
    let d = (a_rad - b_rad).rem_euclid(period);
    d.min(period - d)
}

/// SplitMix64 (Steele, Lea, Flood 2014): a small, seedable generator that gives the same stream
/// on every platform. What every seeded draw of slp uses (the planner's sampling, generated
/// scenarios, injected noise).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    /// A stream from `seed`.
    #[must_use]
    pub const fn new(seed: u64) -> Self {
        Self(seed)
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `[0, 1)`, 53 bits.
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in `[lo, hi)`.
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next_f64()
    }

    /// Uniform in `0..n` by the multiply-shift of the next 64 bits (`n > 0`; 0 for `n == 0`).
    pub fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            return 0;
        }
        ((u128::from(self.next_u64()) * n as u128) >> 64) as usize
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn angles_in_range_come_back_unchanged_and_others_land_in_range() {
        for a in [0.0, 1e-17, -1e-17, 0.3, -0.3, PI, -PI + 1e-12, 3.0, -3.0] {
            assert_eq!(wrap_angle(a).to_bits(), a.to_bits(), "{a}");
        }
        assert_eq!(wrap_angle(-PI), PI);
        for k in -5..=5 {
            for a in [0.1, -0.1, 2.0, -2.0] {
                let w = wrap_angle(a + f64::from(k) * TAU);
                assert!(w > -PI && w <= PI);
                assert!((w - a).abs() < 1e-12, "{a} + {k} tau -> {w}");
            }
        }
    }

    #[test]
    fn heading_distances_fold_by_the_period() {
        assert!((angle_error(0.1, -0.1, TAU) - 0.2).abs() < 1e-15);
        assert!((angle_error(PI - 0.05, -PI + 0.05, TAU) - 0.1).abs() < 1e-12);
        // A rectangle turned half a turn is the same outline; a square a quarter turn.
        assert!(angle_error(0.3 + PI, 0.3, PI) < 1e-12);
        assert!((angle_error(0.3 + 1.5, 0.3, PI / 2.0) - (PI / 2.0 - 1.5)).abs() < 1e-12);
        assert!(angle_error(f64::NAN, 0.0, TAU).is_nan());
    }

    #[test]
    fn splitmix64_gives_the_published_stream() {
        // The reference values of the generator for seed 1234567 (Vigna's splitmix64.c).
        let mut r = SplitMix64::new(1_234_567);
        let want = [
            6_457_827_717_110_365_317_u64,
            3_203_168_211_198_807_973,
            9_817_491_932_198_370_423,
        ];
        for w in want {
            assert_eq!(r.next_u64(), w);
        }
        let mut u = SplitMix64::new(7);
        assert!(
            (0..1000)
                .map(|_| u.next_f64())
                .all(|x| (0.0..1.0).contains(&x))
        );
    }
}
