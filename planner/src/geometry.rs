//! Planar geometry of box footprints for the planner's collision checks: corners, the exact
//! rectangle-rectangle test (separating axes, then the exact distance when a margin is asked
//! for), a box on the table, and the pusher as a disc or a swept disc.
//!
//! # Frames
//! Everything is in the world (table) frame of [`PlanarPose`], metres; a footprint's body axes
//! are x along its length, y along its width, as in [`crate::push`].

use serde::{Deserialize, Serialize};
use slp_hal::PlanarPose;

use crate::push::BoxSize;

/// The table area boxes may use (world frame, metres): an axis-aligned rectangle.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Table {
    /// Centre x, y.
    pub center_m: [f64; 2],
    /// Extent along x and y.
    pub size_m: [f64; 2],
}

impl Table {
    /// `[x_min, x_max, y_min, y_max]`.
    #[must_use]
    pub fn bounds(&self) -> [f64; 4] {
        [
            self.center_m[0] - 0.5 * self.size_m[0],
            self.center_m[0] + 0.5 * self.size_m[0],
            self.center_m[1] - 0.5 * self.size_m[1],
            self.center_m[1] + 0.5 * self.size_m[1],
        ]
    }
}

/// A box's footprint on the table: where it is and how large it is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Footprint {
    /// Pose of the box centre.
    pub pose: PlanarPose,
    /// Length (body x) and width (body y).
    pub size: BoxSize,
}

impl Footprint {
    /// A footprint; not validated.
    #[must_use]
    pub const fn new(pose: PlanarPose, size: BoxSize) -> Self {
        Self { pose, size }
    }

    /// Half the length and half the width.
    #[must_use]
    pub fn half_extents(&self) -> [f64; 2] {
        [0.5 * self.size.length_m, 0.5 * self.size.width_m]
    }

    /// The four corners, counter-clockwise from `(+l/2, +w/2)` in body axes, world frame.
    #[must_use]
    pub fn corners(&self) -> [[f64; 2]; 4] {
        let [hx, hy] = self.half_extents();
        let (s, c) = self.pose.theta_rad.sin_cos();
        let p = |bx: f64, by: f64| {
            [
                self.pose.x_m + c * bx - s * by,
                self.pose.y_m + s * bx + c * by,
            ]
        };
        [p(hx, hy), p(-hx, hy), p(-hx, -hy), p(hx, -hy)]
    }

    /// The world directions of body x and body y.
    fn axes(&self) -> [[f64; 2]; 2] {
        let (s, c) = self.pose.theta_rad.sin_cos();
        [[c, s], [-s, c]]
    }

    /// A world point in body axes.
    fn body_point(&self, p: [f64; 2]) -> [f64; 2] {
        self.pose.inverse_transform_point(p)
    }

    /// Distance from a world point to the footprint; 0 inside or on the boundary.
    #[must_use]
    pub fn distance_to_point(&self, p: [f64; 2]) -> f64 {
        let [hx, hy] = self.half_extents();
        let q = self.body_point(p);
        let dx = (q[0].abs() - hx).max(0.0);
        let dy = (q[1].abs() - hy).max(0.0);
        dx.hypot(dy)
    }

    /// Distance from the segment `a`-`b` (world) to the footprint; 0 when they meet.
    #[must_use]
    pub fn distance_to_segment(&self, a: [f64; 2], b: [f64; 2]) -> f64 {
        let [hx, hy] = self.half_extents();
        let pa = self.body_point(a);
        let pb = self.body_point(b);
        if segment_meets_box(pa, pb, hx, hy) {
            return 0.0;
        }
        // Disjoint convex sets: the closest pair has a vertex of one of them.
        let mut d = self.distance_to_point(a).min(self.distance_to_point(b));
        for c in [[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]] {
            d = d.min(point_segment_distance(c, pa, pb));
        }
        d
    }
}

/// Liang-Barsky: whether the segment `a`-`b` meets the closed box `[-hx, hx] x [-hy, hy]`.
fn segment_meets_box(a: [f64; 2], b: [f64; 2], hx: f64, hy: f64) -> bool {
    let d = [b[0] - a[0], b[1] - a[1]];
    let (mut t0, mut t1) = (0.0_f64, 1.0_f64);
    for (p, q) in [
        (-d[0], a[0] + hx),
        (d[0], hx - a[0]),
        (-d[1], a[1] + hy),
        (d[1], hy - a[1]),
    ] {
        if p == 0.0 {
            if q < 0.0 {
                return false;
            }
        } else {
            let r = q / p;
            if p < 0.0 {
                t0 = t0.max(r);
            } else {
                t1 = t1.min(r);
            }
            if t0 > t1 {
                return false;
            }
        }
    }
    true
}

/// Distance from point `p` to the segment `a`-`b`.
fn point_segment_distance(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let d = [b[0] - a[0], b[1] - a[1]];
    let len2 = d[0] * d[0] + d[1] * d[1];
    let t = if len2 > 0.0 {
        (((p[0] - a[0]) * d[0] + (p[1] - a[1]) * d[1]) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p[0] - a[0] - t * d[0]).hypot(p[1] - a[1] - t * d[1])
}

/// The four corners of a footprint (see [`Footprint::corners`]).
#[must_use]
pub fn corners(pose: &PlanarPose, size: BoxSize) -> [[f64; 2]; 4] {
    Footprint::new(*pose, size).corners()
}

/// The largest gap between the projections of `a` and `b` on the four edge normals (the
/// separating axes). Negative: the interiors overlap (by at least that much on every axis);
/// zero: they touch; positive: a lower bound of their distance.
#[must_use]
pub fn axis_gap(a: &Footprint, b: &Footprint) -> f64 {
    let ca = a.corners();
    let cb = b.corners();
    let mut gap = f64::NEG_INFINITY;
    for axis in a.axes().into_iter().chain(b.axes()) {
        let proj = |c: &[[f64; 2]; 4]| {
            c.iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
                    let s = p[0] * axis[0] + p[1] * axis[1];
                    (lo.min(s), hi.max(s))
                })
        };
        let (a0, a1) = proj(&ca);
        let (b0, b1) = proj(&cb);
        gap = gap.max((b0 - a1).max(a0 - b1));
    }
    gap
}

/// The distance between two footprints; 0 when they touch or overlap.
#[must_use]
pub fn separation(a: &Footprint, b: &Footprint) -> f64 {
    if axis_gap(a, b) <= 0.0 {
        return 0.0;
    }
    exact_distance(a, b)
}

/// Vertex-edge distances of two disjoint rectangles.
fn exact_distance(a: &Footprint, b: &Footprint) -> f64 {
    let ca = a.corners();
    let cb = b.corners();
    let mut d = f64::INFINITY;
    for k in 0..4 {
        let (a0, a1) = (ca[k], ca[(k + 1) % 4]);
        let (b0, b1) = (cb[k], cb[(k + 1) % 4]);
        for j in 0..4 {
            d = d.min(point_segment_distance(cb[j], a0, a1));
            d = d.min(point_segment_distance(ca[j], b0, b1));
        }
    }
    d
}

/// Whether two footprints collide with a margin: for `margin_m > 0`, whether they come closer
/// than `margin_m` (exact: the separating-axis test, then the exact distance when it is
/// inconclusive); for `margin_m <= 0`, whether their interiors overlap (touching is not an
/// overlap).
#[must_use]
pub fn overlap(a: &Footprint, b: &Footprint, margin_m: f64) -> bool {
    let gap = axis_gap(a, b);
    if gap < 0.0 {
        return true;
    }
    if margin_m <= 0.0 || gap >= margin_m {
        return false;
    }
    exact_distance(a, b) < margin_m
}

/// How far the footprint sticks out of the table: the largest excess of a corner beyond the
/// table's bounds, metres. Negative: every corner is inside, by at least that much.
#[must_use]
pub fn table_excess(fp: &Footprint, table: &Table) -> f64 {
    let [x0, x1, y0, y1] = table.bounds();
    fp.corners().iter().fold(f64::NEG_INFINITY, |e, p| {
        e.max(x0 - p[0])
            .max(p[0] - x1)
            .max(y0 - p[1])
            .max(p[1] - y1)
    })
}

/// Whether every corner of the footprint lies at least `margin_m` inside the table.
#[must_use]
pub fn inside_table(fp: &Footprint, table: &Table, margin_m: f64) -> bool {
    table_excess(fp, table) <= -margin_m
}

/// Whether a disc (the pusher seen from above: its radius plus a margin) overlaps the
/// footprint: its centre is closer than `radius_m` to it.
#[must_use]
pub fn disc_overlaps(center: [f64; 2], radius_m: f64, fp: &Footprint) -> bool {
    fp.distance_to_point(center) < radius_m
}

/// Whether a disc of `radius_m` swept along the polyline `path` (its centre's successive
/// positions) overlaps the footprint. A one-point path is a disc; an empty path overlaps
/// nothing.
#[must_use]
pub fn path_overlaps(path: &[[f64; 2]], radius_m: f64, fp: &Footprint) -> bool {
    match path {
        [] => false,
        [p] => disc_overlaps(*p, radius_m, fp),
        _ => path
            .windows(2)
            .any(|w| fp.distance_to_segment(w[0], w[1]) < radius_m),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fp(x: f64, y: f64, th: f64, l: f64, w: f64) -> Footprint {
        Footprint::new(PlanarPose::new(x, y, th), BoxSize::new(l, w))
    }

    #[test]
    fn distance_of_axis_aligned_boxes() {
        let a = fp(0.0, 0.0, 0.0, 0.1, 0.1);
        let b = fp(0.13, 0.0, 0.0, 0.1, 0.1);
        assert!((separation(&a, &b) - 0.03).abs() < 1e-12);
        let c = fp(0.13, 0.14, 0.0, 0.1, 0.1);
        assert!((separation(&a, &c) - 0.05).abs() < 1e-12);
        assert!(overlap(&a, &c, 0.051));
        assert!(!overlap(&a, &c, 0.049));
    }

    #[test]
    fn segment_through_box_meets_it() {
        let a = fp(0.0, 0.0, 0.3, 0.1, 0.05);
        assert_eq!(a.distance_to_segment([-1.0, 0.0], [1.0, 0.0]), 0.0);
        let d = a.distance_to_segment([-1.0, 0.5], [1.0, 0.5]);
        assert!(d > 0.4 && d < 0.5);
    }
}
