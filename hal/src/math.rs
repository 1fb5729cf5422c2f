//! Small numeric vocabulary every crate shares: the angle wrap, the heading distance, the
//! percentile and the seeded generator.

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
    let d = rem_euclid_near(a_rad - b_rad, period);
    d.min(period - d)
}

/// `x.rem_euclid(period)`, bit for bit, without its `fmod` for `x` within four periods of zero
/// (the planner's nearest-neighbour search takes this for every node; a square's period is
/// `pi / 2`, so two headings in `[-pi, pi]` differ by up to four of them).
///
/// `fmod` returns the exact `|x| - n period` with the sign of `x`. Taking off `2 period` from
/// `|x|` in `[2 period, 4 period)` and `period` from `|x|` in `[period, 2 period)` is exact
/// (Sterbenz), so it reaches the same value; `rem_euclid` then adds `period` to a negative
/// remainder, as here (a zero one stays `-0.0`). NaN, far angles and odd periods go to
/// `rem_euclid` itself.
#[inline]
fn rem_euclid_near(x: f64, period: f64) -> f64 {
    let twice = 2.0 * period;
    let y = x.abs();
    if !(period > 0.0 && twice < f64::INFINITY && y < 2.0 * twice) {
        return x.rem_euclid(period);
    }
    let mut r = if y >= twice { y - twice } else { y };
    if r >= period {
        r -= period;
    }
    if x.is_sign_positive() {
        r
    } else if r == 0.0 {
        -0.0
    } else {
        -r + period
    }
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

/// The nearest-rank `p` quantile (0 < p <= 1) of samples sorted in ascending order: the
/// smallest sample with at least a fraction `p` of the samples at or below it; 0 when empty.
/// The one percentile of every bench, survey and report (the control loop's binned histogram
/// applies the same rank to its bins).
#[must_use]
pub fn percentile(sorted: &[f64], p: f64) -> f64 {
    let n = sorted.len();
    if n == 0 {
        return 0.0;
    }
    #[allow(
        clippy::cast_possible_truncation,
        clippy::cast_sign_loss,
        clippy::cast_precision_loss
    )]
    let rank = (n as f64 * p).ceil() as usize;
    sorted[rank.clamp(1, n) - 1]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_percentile_is_the_nearest_rank() {
        let v: Vec<f64> = (1..=10).map(f64::from).collect();
        assert_eq!(percentile(&v, 0.5), 5.0);
        assert_eq!(percentile(&v, 0.9), 9.0);
        assert_eq!(percentile(&v, 0.91), 10.0);
        assert_eq!(percentile(&v, 1.0), 10.0);
        assert_eq!(percentile(&v, 1e-9), 1.0);
        assert_eq!(percentile(&[], 0.5), 0.0);
        assert_eq!(percentile(&[7.0], 0.99), 7.0);
    }

    #[test]
    fn the_near_remainder_is_rem_euclid_bit_for_bit() {
        let mut rng = SplitMix64::new(7);
        for period in [
            TAU,
            PI,
            PI / 2.0,
            1.0,
            0.1,
            3.7e-9,
            f64::INFINITY,
            0.0,
            -1.0,
        ] {
            let mut xs = vec![
                0.0,
                -0.0,
                period,
                -period,
                2.0 * period,
                -2.0 * period,
                f64::NAN,
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::MIN_POSITIVE,
                -f64::MIN_POSITIVE,
            ];
            for edge in [
                period,
                -period,
                2.0 * period,
                -2.0 * period,
                4.0 * period,
                -4.0 * period,
                0.0,
            ] {
                xs.push(next_down(edge));
                xs.push(next_up(edge));
            }
            for _ in 0..20_000 {
                xs.push((rng.next_f64() * 8.0 - 4.0) * period);
                xs.push((rng.next_f64() * 2.0 - 1.0) * 1e3);
            }
            for x in xs {
                assert_eq!(
                    rem_euclid_near(x, period).to_bits(),
                    x.rem_euclid(period).to_bits(),
                    "{x:e} mod {period:e}"
                );
            }
        }
    }

    fn next_up(x: f64) -> f64 {
        if x.is_nan() || x == f64::INFINITY {
            x
        } else if x == 0.0 {
            f64::from_bits(1)
        } else if x > 0.0 {
            f64::from_bits(x.to_bits() + 1)
        } else {
            f64::from_bits(x.to_bits() - 1)
        }
    }

    fn next_down(x: f64) -> f64 {
        -next_up(-x)
    }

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
