//! Where a box's bottom touches the table: the scenario key `support` of a `[[box]]` and the
//! support points it stands for.
//!
//! The simulator stands each box on small spheres at these points (the `world` module docs).
//! The supports are rigid and alike, so the table's normal forces on them follow from statics
//! with equal, linear support stiffness: at rest `N_i = W (d + a x_i + b y_i)`, the plane
//! through the points that carries the weight `W` with no moment about the centre of mass (the
//! box's centre); under a push the tipping moment tilts that plane. A layout whose points are
//! centred and symmetric carries equal loads at rest; any other carries unequal ones, so a
//! layout is a pressure distribution: [`SupportKind::Random`] is a random pressure realised by
//! random positions. There is no per-support weight: rapier's contacts give each support its
//! load, and the table's friction at a support is `mu` times that load.
//!
//! This is truth, like a box's mass and friction: the robot's side of the stack must not read it.

use core::fmt;

use serde::{Serialize, Serializer};
use slp_hal::math::SplitMix64;

/// Supports other than the uniform grid lie within this fraction of the footprint's half
/// extents from its centre (5 % of each side inside its edges), so a support sphere of radius
/// up to 5 % of the shorter side stays under the box.
pub const SUPPORT_EXTENT: f64 = 0.9;

/// Points of [`SupportKind::Ring`].
pub const RING_POINTS: usize = 12;

/// Fewest and most points of [`SupportKind::Random`].
pub const RANDOM_POINTS: (usize, usize) = (4, 9);

/// The least load at rest of any support of a [`SupportKind::Random`] layout, as a fraction of
/// an equal share `W / k`: a drawn layout that would carry less on some support is drawn again.
/// It keeps the centre of mass well inside the supports (a layout with a support near lift-off
/// would tip under a small push).
pub const RANDOM_MIN_REST_SHARE: f64 = 0.3;

/// Draws of a [`SupportKind::Random`] layout before it falls back on the four corners (none of
/// seeds 0 to 9999 needs more than a few dozen).
const RANDOM_TRIES: usize = 10_000;

/// The key `support` of a `[[box]]`: how the box's weight is spread over its bottom face.
///
/// In a file: `support = "uniform"` (the default), `"corners"`, `"ring"` or `"random:SEED"`
/// (`SEED` a whole number from 0 to 2^64 - 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SupportKind {
    /// An `n x n` grid at the centres of equal cells of the footprint (`n` is the simulator's
    /// `SimConfig::support_grid`, default 4): the midpoint rule of a uniform pressure.
    #[default]
    Uniform,
    /// Four points at the corners of the footprint shrunk to [`SUPPORT_EXTENT`]: a box on four
    /// feet.
    Corners,
    /// [`RING_POINTS`] points evenly spaced along the perimeter of the footprint shrunk to
    /// [`SUPPORT_EXTENT`], none inside: a box that rests on its walls.
    Ring,
    /// 4 to 9 points drawn uniformly inside the footprint shrunk to [`SUPPORT_EXTENT`] by a
    /// stream seeded with `seed`; each carries at least [`RANDOM_MIN_REST_SHARE`] of an equal
    /// share at rest.
    Random {
        /// The layout's seed: the same seed gives the same points for the same footprint.
        seed: u64,
    },
}

impl SupportKind {
    /// The values the key accepts, for messages.
    pub const EXPECTED: &'static str = "\"uniform\" (the default), \"corners\", \"ring\" or \"random:SEED\" (SEED a whole number 0 to 18446744073709551615)";

    /// The key's value as written in a file.
    ///
    /// # Errors
    /// A message saying what was given and what is accepted ([`Self::EXPECTED`]).
    pub fn parse(s: &str) -> Result<Self, String> {
        match s {
            "uniform" => Ok(Self::Uniform),
            "corners" => Ok(Self::Corners),
            "ring" => Ok(Self::Ring),
            _ => match s.strip_prefix("random:") {
                Some(seed) => seed
                    .parse::<u64>()
                    .map(|seed| Self::Random { seed })
                    .map_err(|_| {
                        format!(
                            "\"{s}\": the seed `{seed}` is not a whole number from 0 to 18446744073709551615"
                        )
                    }),
                None => Err(format!("\"{s}\" is not a support; expected {}", Self::EXPECTED)),
            },
        }
    }

    /// True for the default, [`SupportKind::Uniform`] (which a written scenario leaves out).
    #[must_use]
    pub fn is_uniform(&self) -> bool {
        *self == Self::Uniform
    }

    /// The support points of a `length_m x breadth_m` footprint in the box's body frame (x along
    /// its length), metres; `grid` is the uniform grid's `n` (ignored by the other kinds).
    /// Uniform: row by row along the length, the order the simulator inserts them in.
    #[must_use]
    pub fn points_body(&self, length_m: f64, breadth_m: f64, grid: usize) -> Vec<[f64; 2]> {
        let (hx, hy) = (
            0.5 * SUPPORT_EXTENT * length_m,
            0.5 * SUPPORT_EXTENT * breadth_m,
        );
        match *self {
            Self::Uniform => {
                let n = grid;
                let mut out = Vec::with_capacity(n * n);
                for ix in 0..n {
                    for iy in 0..n {
                        out.push([
                            ((ix as f64 + 0.5) / n as f64 - 0.5) * length_m,
                            ((iy as f64 + 0.5) / n as f64 - 0.5) * breadth_m,
                        ]);
                    }
                }
                out
            }
            Self::Corners => vec![[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]],
            Self::Ring => ring(hx, hy),
            Self::Random { seed } => random(hx, hy, seed),
        }
    }
}

/// [`RING_POINTS`] points at equal arc length along the rectangle `|x| = hx`, `|y| = hy`,
/// counter-clockwise from `(hx, 0)`: symmetric about both axes.
fn ring(hx: f64, hy: f64) -> Vec<[f64; 2]> {
    let perimeter = 4.0 * (hx + hy);
    (0..RING_POINTS)
        .map(|k| {
            // Arc length from (hx, 0), folded into the first quarter's path (hx, 0) -> (hx, hy)
            // -> (0, hy) of length hx + hy, then mirrored into its quadrant.
            let s = perimeter * k as f64 / RING_POINTS as f64;
            let quarter = hx + hy;
            let q = (s / quarter).floor();
            let u = s - q * quarter;
            // Odd quarters run the other way, so reflect their arc length.
            let u = if (q as usize) % 2 == 1 {
                quarter - u
            } else {
                u
            };
            let p = if u <= hy {
                [hx, u]
            } else {
                [hx - (u - hy), hy]
            };
            match q as usize % 4 {
                0 => p,
                1 => [-p[0], p[1]],
                2 => [-p[0], -p[1]],
                _ => [p[0], -p[1]],
            }
        })
        .collect()
}

/// A seeded layout of [`RANDOM_POINTS`] points in `|x| <= hx`, `|y| <= hy` whose rest loads
/// ([`rest_shares`]) are each at least [`RANDOM_MIN_REST_SHARE`] of an equal share.
fn random(hx: f64, hy: f64, seed: u64) -> Vec<[f64; 2]> {
    let mut rng = SplitMix64::new(seed ^ 0x5077_0a75_0000_0000);
    let (lo, hi) = RANDOM_POINTS;
    for _ in 0..RANDOM_TRIES {
        let k = lo + rng.below(hi - lo + 1);
        let pts: Vec<[f64; 2]> = (0..k)
            .map(|_| [rng.range(-hx, hx), rng.range(-hy, hy)])
            .collect();
        let ok = rest_shares(&pts).is_some_and(|shares| {
            shares
                .iter()
                .all(|&s| s >= RANDOM_MIN_REST_SHARE / k as f64)
        });
        if ok {
            return pts;
        }
    }
    vec![[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]]
}

/// The fraction of the weight each of `points` carries at rest on equal linear supports: `c .
/// (1, x_i, y_i)` with `sum_i (1, x_i, y_i)^T (1, x_i, y_i) c = (1, 0, 0)` (the plane of loads
/// that carries the weight with no moment about the origin). `None` for points on one line.
/// Negative shares mean the linear model would lift those supports off.
#[must_use]
pub fn rest_shares(points: &[[f64; 2]]) -> Option<Vec<f64>> {
    let mut a = nalgebra::Matrix3::<f64>::zeros();
    for p in points {
        let v = nalgebra::Vector3::new(1.0, p[0], p[1]);
        a += v * v.transpose();
    }
    // Scale-free singularity test: points on one line leave the matrix of their centred
    // second moments singular.
    let n = points.len() as f64;
    if n < 3.0 {
        return None;
    }
    let (mx, my) = (a[(0, 1)] / n, a[(0, 2)] / n);
    let sxx = a[(1, 1)] / n - mx * mx;
    let syy = a[(2, 2)] / n - my * my;
    let sxy = a[(1, 2)] / n - mx * my;
    let det = sxx * syy - sxy * sxy;
    if det.is_nan() || det <= 1e-12 * (sxx + syy).powi(2) {
        return None;
    }
    let c = a.try_inverse()? * nalgebra::Vector3::new(1.0, 0.0, 0.0);
    Some(
        points
            .iter()
            .map(|p| c[0] + c[1] * p[0] + c[2] * p[1])
            .collect(),
    )
}

impl fmt::Display for SupportKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Uniform => f.write_str("uniform"),
            Self::Corners => f.write_str("corners"),
            Self::Ring => f.write_str("ring"),
            Self::Random { seed } => write!(f, "random:{seed}"),
        }
    }
}

impl Serialize for SupportKind {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_key_reads_back_what_it_writes() {
        for k in [
            SupportKind::Uniform,
            SupportKind::Corners,
            SupportKind::Ring,
            SupportKind::Random { seed: 0 },
            SupportKind::Random { seed: u64::MAX },
        ] {
            assert_eq!(SupportKind::parse(&k.to_string()), Ok(k));
        }
        for bad in [
            "",
            "Uniform",
            "grid",
            "random",
            "random:",
            "random:-1",
            "random:x",
            " ring",
        ] {
            let e = SupportKind::parse(bad).unwrap_err();
            assert!(e.contains(&format!("\"{bad}\"")), "{e}");
        }
        assert_eq!(
            SupportKind::parse("random:18446744073709551616").unwrap_err(),
            "\"random:18446744073709551616\": the seed `18446744073709551616` is not a whole number from 0 to 18446744073709551615"
        );
    }

    #[test]
    fn corners_and_ring_lie_on_the_inset_rectangle_and_are_symmetric() {
        let (l, w) = (0.12, 0.05);
        let (hx, hy) = (0.054, 0.0225);
        let c = SupportKind::Corners.points_body(l, w, 4);
        assert_eq!(c.len(), 4);
        for p in &c {
            assert!((p[0].abs() - hx).abs() < 1e-15 && (p[1].abs() - hy).abs() < 1e-15);
        }
        let r = SupportKind::Ring.points_body(l, w, 4);
        assert_eq!(r.len(), RING_POINTS);
        for p in &r {
            let on_x = (p[0].abs() - hx).abs() < 1e-12 && p[1].abs() <= hy + 1e-12;
            let on_y = (p[1].abs() - hy).abs() < 1e-12 && p[0].abs() <= hx + 1e-12;
            assert!(on_x || on_y, "{p:?} is inside the ring");
        }
        // Equal arc length between neighbours along the perimeter 4 (hx + hy).
        let step = 4.0 * (hx + hy) / RING_POINTS as f64;
        for k in 0..RING_POINTS {
            let (a, b) = (r[k], r[(k + 1) % RING_POINTS]);
            let d = (a[0] - b[0]).abs() + (a[1] - b[1]).abs();
            assert!(d <= step + 1e-12, "{k}: {d} > {step}");
        }
        // Mirror images of every point are points too, so both layouts carry equal loads.
        for pts in [&c, &r] {
            for p in pts.iter() {
                for m in [[-p[0], p[1]], [p[0], -p[1]]] {
                    assert!(
                        pts.iter()
                            .any(|q| (q[0] - m[0]).abs() < 1e-12 && (q[1] - m[1]).abs() < 1e-12),
                        "{m:?}"
                    );
                }
            }
            let shares = rest_shares(pts).unwrap();
            for s in &shares {
                assert!((s - 1.0 / pts.len() as f64).abs() < 1e-12, "{shares:?}");
            }
        }
    }

    #[test]
    fn uniform_is_the_grid() {
        let g = SupportKind::Uniform.points_body(0.08, 0.06, 4);
        assert_eq!(g.len(), 16);
        let near =
            |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).abs() < 1e-15 && (a[1] - b[1]).abs() < 1e-15;
        assert!(near(g[0], [-0.03, -0.0225]), "{:?}", g[0]);
        assert!(near(g[1], [-0.03, -0.0075]), "{:?}", g[1]);
        assert!(near(g[15], [0.03, 0.0225]), "{:?}", g[15]);
        assert_eq!(SupportKind::Uniform.points_body(0.08, 0.06, 3).len(), 9);
    }

    #[test]
    fn random_layouts_are_seeded_inside_the_footprint_and_carry_the_box() {
        let (l, w) = (0.08, 0.06);
        let mut counts = [0usize; 10];
        for seed in 0..2000 {
            let k = SupportKind::Random { seed };
            let p = k.points_body(l, w, 4);
            assert_eq!(p, k.points_body(l, w, 4), "seed {seed}");
            assert!((4..=9).contains(&p.len()), "seed {seed}");
            counts[p.len()] += 1;
            for q in &p {
                assert!(
                    q[0].abs() <= 0.036 && q[1].abs() <= 0.027,
                    "seed {seed}: {q:?}"
                );
            }
            let shares = rest_shares(&p).unwrap();
            let total: f64 = shares.iter().sum();
            assert!((total - 1.0).abs() < 1e-12);
            for s in &shares {
                assert!(
                    *s >= 0.3 / p.len() as f64 - 1e-12,
                    "seed {seed}: {shares:?}"
                );
            }
            // No moment about the centre at rest.
            let mx: f64 = shares.iter().zip(&p).map(|(s, q)| s * q[0]).sum();
            let my: f64 = shares.iter().zip(&p).map(|(s, q)| s * q[1]).sum();
            assert!(mx.abs() < 1e-14 && my.abs() < 1e-14);
        }
        // Every count is drawn, and not the fallback's corners every time.
        assert!(counts[4..=9].iter().all(|&c| c > 100), "{counts:?}");
        let a = SupportKind::Random { seed: 1 }.points_body(l, w, 4);
        let b = SupportKind::Random { seed: 2 }.points_body(l, w, 4);
        assert_ne!(a, b);
    }

    #[test]
    fn points_on_a_line_have_no_rest_loads() {
        assert!(rest_shares(&[[0.0, 0.0], [0.01, 0.01], [0.02, 0.02]]).is_none());
        assert!(rest_shares(&[[0.0, 0.0], [0.01, 0.0]]).is_none());
        assert!(rest_shares(&[[0.01, 0.0], [-0.01, 0.0], [0.0, 0.01]]).is_some());
    }
}
