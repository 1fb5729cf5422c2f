//! Boxes that touch: a blob of the threshold mask that holds more of the expected boxes than
//! identification found in it is split into those boxes, using what perception knows of them
//! (their sizes, and where each was last seen).
//!
//! Two boxes face to face, closer than a pixel, are one blob whose outline is a rectangle (two
//! 8 x 5 cm boxes side by side look like one 8 x 10 cm box), so identification's own split
//! ([`crate::identify`]: separate blobs, erosion) cannot part them. Here, for each blob:
//!
//! 1. Members: the expected boxes ([`ExpectedBox`], in image terms) whose expected centre lies
//!    on the blob. A blob is split when it holds two or more members, fewer detections than
//!    members (or as many, all from identification's own split, and every member's size is
//!    given), and an area nearer the members' summed area than the largest member's (so one
//!    big box with a small box's last position on it stays one box).
//! 2. Fit: the members' rectangles, of their known image sizes, are placed into the blob's mask
//!    by a pattern search over each centre and angle, minimising the pixels the rectangles and
//!    the mask disagree on plus the rectangles' overlap. The search starts from where the
//!    members were expected (their last sightings, moved with the blob) and, for two members,
//!    from every way the two rectangles tile the blob's own rectangle (two boxes face to face
//!    make a rectangle of the summed side); the lowest cost wins. A fit that leaves more than
//!    [`SplitConfig::max_mismatch`] of the blob unexplained is dropped (the detections stay).
//! 3. Sides: each fitted rectangle's sides are measured on the grey image as identification
//!    measures a single box's, keeping only edge points within 2 px of the fitted side with
//!    no top face beyond them: a side against a neighbour is not seen. A box's angle comes
//!    from its seen sides; along each axis its extent is measured when both sides are seen,
//!    else the known size is laid off from the side that is seen.
//!
//! The boxes of a split are detections with `split: true`, reported with the label they were
//! fitted as ([`SplitBox`]), so the pipeline places them at their known height and consumers
//! can weigh them lower.
//!
//! # Limits
//! - Sizes must be known, given or measured on an earlier frame; a box never seen alone and of
//!   unknown size cannot be split out.
//! - Where two boxes meet along a side, where one ends and the other begins comes from the
//!   known sizes, not from the image: a size that is wrong moves the split line.
//! - Members are found by position. A box that has moved onto a blob from farther than the
//!   reach since it was last seen joins it only when the blob's area beyond its other members'
//!   is about the box's own ([`SplitConfig::moved_reach_lengths`]); it is then placed first in
//!   that remainder, not where it was seen. Two boxes that moved onto one blob are fitted from
//!   their last angles only.
//! - Three or more members in one blob are fitted from their expected places only (the tilings
//!   are for two).
//! - A side running into a narrow wedge between two boxes (a pair bent a few degrees) is
//!   measured short of its length; such a box's heading is the least sure (1.6 degrees off in
//!   `perception/tests/sim_accuracy.rs`'s bent pair).
//! - Placing a split's boxes at their height needs the projective camera; with a plane map
//!   only they are mapped as any other detection.
//!
//! # Frames
//! Image coordinates as in [`crate::identify`].

use image::GrayImage;
use imageproc::region_labelling::{Connectivity, connected_components};
use serde::Serialize;

use crate::identify::{
    Detection, Identification, IdentifyConfig, ImageRect, RejectReason, Rejection, SideScratch,
    bright_on_dark, fit_line, measure_sides, min_area_rect, wrap_half_pi,
};

/// Settings of the split.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SplitConfig {
    /// Split blobs at all. Default on.
    pub enabled: bool,
    /// A fit is kept only when the pixels it disagrees on with the blob (mask pixels outside
    /// every rectangle, rectangle pixels off the mask, overlaps) are at most this fraction of
    /// the blob's area. Default 0.12.
    pub max_mismatch: f64,
    /// An expected centre within this of a blob's pixel makes the box a member, pixels.
    /// Default 3.
    pub member_reach_px: f64,
    /// A box whose expected centre lies on no blob (it has moved since it was last seen) joins
    /// the nearest blob whose centroid is within this many of its lengths and whose area beyond
    /// its members' is the box's own, within a half (see [`assign_moved`]). Default 4: a push
    /// carries a box up to about two of its lengths. 0: such a box is no member.
    pub moved_reach_lengths: f64,
}

impl Default for SplitConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            max_mismatch: 0.12,
            member_reach_px: 3.0,
            moved_reach_lengths: 4.0,
        }
    }
}

/// A box the split may find, in image terms.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExpectedBox {
    /// Its label.
    pub label: usize,
    /// Where its top face's centre is expected, pixels.
    pub center_px: [f64; 2],
    /// The angle of its top face's length axis when known (from `+u` towards `+v`), radians.
    pub theta_rad: Option<f64>,
    /// Its top face's length and breadth in the image, pixels, `[0] >= [1]`.
    pub size_px: [f64; 2],
    /// Whether the size is the box's own (given), not one measured on an earlier frame.
    pub size_known: bool,
}

/// A detection that came from a split.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SplitBox {
    /// Index into the identification's detections.
    pub detection: usize,
    /// The label of the expected box it was fitted as.
    pub label: usize,
    /// Which of its rectangle's sides (`+e1, +e2, -e1, -e2`) were measured on the image.
    pub sides_seen: [bool; 4],
}

/// A rectangle under fit: centre, angle of the first extent's axis, the two extents.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Rect5 {
    c: [f64; 2],
    th: f64,
    ext: [f64; 2],
}

impl Rect5 {
    fn image_rect(&self) -> ImageRect {
        ImageRect {
            center_px: self.c,
            theta_rad: wrap_half_pi(self.th),
            length_px: self.ext[0],
            breadth_px: self.ext[1],
        }
    }
}

/// The blob under fit: its pixels (1) in a window of the frame.
struct Window {
    x0: i64,
    y0: i64,
    w: usize,
    h: usize,
    mask: Vec<u8>,
    area: f64,
}

impl Window {
    /// Disagreement of the rectangles with the blob: for each pixel, the squared difference of
    /// the rectangles' (anti-aliased) union and the mask, plus any coverage beyond one.
    fn cost(&self, rects: &[Rect5]) -> f64 {
        let mut total = 0.0;
        let axes: Vec<([f64; 2], [f64; 2])> = rects
            .iter()
            .map(|r| {
                let (s, c) = r.th.sin_cos();
                ([c, s], [-s, c])
            })
            .collect();
        for j in 0..self.h {
            let y = (self.y0 + j as i64) as f64 + 0.5;
            for i in 0..self.w {
                let x = (self.x0 + i as i64) as f64 + 0.5;
                let mut u = 0.0;
                for (r, (e1, e2)) in rects.iter().zip(&axes) {
                    let d = [x - r.c[0], y - r.c[1]];
                    let s = (d[0] * e1[0] + d[1] * e1[1]).abs() - r.ext[0] / 2.0;
                    let t = (d[0] * e2[0] + d[1] * e2[1]).abs() - r.ext[1] / 2.0;
                    u += (0.5 - s.max(t)).clamp(0.0, 1.0);
                }
                let m = f64::from(self.mask[j * self.w + i]);
                let e = u.min(1.0) - m;
                total += e * e + (u - 1.0).max(0.0);
            }
        }
        total
    }
}

/// Pattern search over every rectangle's centre and angle, from `steps` down to `min_step`
/// (the centre's step, pixels; the angle's is a tenth of it in radians).
fn optimise(win: &Window, rects: &mut [Rect5], step_px: f64, min_step_px: f64) -> f64 {
    let mut best = win.cost(rects);
    let mut step = step_px;
    for _ in 0..400 {
        if step < min_step_px {
            break;
        }
        let mut improved = false;
        for k in 0..rects.len() {
            for p in 0..3 {
                for sgn in [1.0, -1.0] {
                    let mut trial = rects[k];
                    match p {
                        0 => trial.c[0] += sgn * step,
                        1 => trial.c[1] += sgn * step,
                        _ => trial.th += sgn * step * 0.02,
                    }
                    let old = std::mem::replace(&mut rects[k], trial);
                    let c = win.cost(rects);
                    if c < best - 1e-9 {
                        best = c;
                        improved = true;
                        break;
                    }
                    rects[k] = old;
                }
            }
        }
        if !improved {
            step /= 2.0;
        }
    }
    best
}

/// Starting placements for `members` in the blob whose own rectangle is `blob`: where they
/// were expected (as they were, and moved so their centroid is the blob's), and for two, the
/// ways two rectangles of their sizes tile `blob` end to end. A member that `moved` here from
/// afar starts instead in what the others leave of the blob ([`remainder_placements`]).
fn initial_placements(
    win: &Window,
    blob: &ImageRect,
    members: &[ExpectedBox],
    moved: &[bool],
) -> Vec<Vec<Rect5>> {
    let mut inits = Vec::new();
    let expected: Vec<Rect5> = members
        .iter()
        .map(|m| Rect5 {
            c: m.center_px,
            th: m.theta_rad.unwrap_or(blob.theta_rad),
            ext: m.size_px,
        })
        .collect();
    if moved.iter().any(|&m| m) {
        inits.extend(remainder_placements(win, &expected, moved));
    }
    let n = expected.len() as f64;
    let mean = expected
        .iter()
        .fold([0.0, 0.0], |a, r| [a[0] + r.c[0] / n, a[1] + r.c[1] / n]);
    let moved: Vec<Rect5> = expected
        .iter()
        .map(|r| Rect5 {
            c: [
                r.c[0] + blob.center_px[0] - mean[0],
                r.c[1] + blob.center_px[1] - mean[1],
            ],
            ..*r
        })
        .collect();
    inits.push(expected);
    inits.push(moved);
    if let [a, b] = members {
        let (e1, e2) = blob.axes();
        let ext = [blob.length_px, blob.breadth_px];
        let mut tilings: Vec<(f64, Vec<Rect5>)> = Vec::new();
        for axis in 0..2 {
            let along = if axis == 0 { e1 } else { e2 };
            let (ext_along, ext_across) = (ext[axis], ext[1 - axis]);
            for turn_a in [false, true] {
                for turn_b in [false, true] {
                    // Extents of each member along and across the tiling axis.
                    let da = if turn_a { a.size_px[1] } else { a.size_px[0] };
                    let qa = if turn_a { a.size_px[0] } else { a.size_px[1] };
                    let db = if turn_b { b.size_px[1] } else { b.size_px[0] };
                    let qb = if turn_b { b.size_px[0] } else { b.size_px[1] };
                    let score = (da + db - ext_along).abs() + (qa.max(qb) - ext_across).abs();
                    let along_th = along[1].atan2(along[0]);
                    let th_of = |turn: bool| {
                        if turn {
                            along_th + std::f64::consts::FRAC_PI_2
                        } else {
                            along_th
                        }
                    };
                    for a_first in [true, false] {
                        let s = if a_first { -1.0 } else { 1.0 };
                        let oa = s * (ext_along / 2.0 - da / 2.0);
                        let ob = -s * (ext_along / 2.0 - db / 2.0);
                        let at = |o: f64| {
                            [
                                blob.center_px[0] + o * along[0],
                                blob.center_px[1] + o * along[1],
                            ]
                        };
                        tilings.push((
                            score,
                            vec![
                                Rect5 {
                                    c: at(oa),
                                    th: th_of(turn_a),
                                    ext: a.size_px,
                                },
                                Rect5 {
                                    c: at(ob),
                                    th: th_of(turn_b),
                                    ext: b.size_px,
                                },
                            ],
                        ));
                    }
                }
            }
        }
        let best = tilings.iter().map(|t| t.0).fold(f64::INFINITY, f64::min);
        inits.extend(
            tilings
                .into_iter()
                .filter(|t| t.0 <= best + 4.0)
                .map(|t| t.1),
        );
    }
    inits
}

/// Placements of the members that `moved` onto the blob, the others where they were expected:
/// each moved one at the centroid of the blob's pixels that no other member's rectangle
/// covers, at its last angle and along and across that remainder's own rectangle.
fn remainder_placements(win: &Window, expected: &[Rect5], moved: &[bool]) -> Vec<Vec<Rect5>> {
    let stayed: Vec<Rect5> = expected
        .iter()
        .zip(moved)
        .filter(|(_, m)| !**m)
        .map(|(r, _)| *r)
        .collect();
    let mut rest: Vec<[f64; 2]> = Vec::new();
    for j in 0..win.h {
        for i in 0..win.w {
            if win.mask[j * win.w + i] == 0 {
                continue;
            }
            let p = [
                (win.x0 + i as i64) as f64 + 0.5,
                (win.y0 + j as i64) as f64 + 0.5,
            ];
            if !stayed.iter().any(|r| r.image_rect().contains(p, 1.0)) {
                rest.push(p);
            }
        }
    }
    let Some(rem) = min_area_rect(&rest) else {
        return Vec::new();
    };
    let n = rest.len() as f64;
    let centroid = rest
        .iter()
        .fold([0.0, 0.0], |a, p| [a[0] + p[0] / n, a[1] + p[1] / n]);
    let mut out = Vec::new();
    for k in 0..3 {
        let rects = expected
            .iter()
            .zip(moved)
            .map(|(r, &m)| {
                if !m {
                    return *r;
                }
                let th = match k {
                    0 => r.th,
                    1 => rem.theta_rad,
                    _ => rem.theta_rad + std::f64::consts::FRAC_PI_2,
                };
                Rect5 {
                    c: centroid,
                    th,
                    ext: r.ext,
                }
            })
            .collect();
        out.push(rects);
    }
    out
}

/// Each label's pixel count and centroid (index 0 is the background's).
fn blob_stats(labels: &image::ImageBuffer<image::Luma<u32>, Vec<u32>>) -> Vec<(f64, [f64; 2])> {
    let mut sums: Vec<(f64, [f64; 2])> = Vec::new();
    for (x, y, l) in labels.enumerate_pixels() {
        let l = l[0] as usize;
        if l == 0 {
            continue;
        }
        if sums.len() <= l {
            sums.resize(l + 1, (0.0, [0.0, 0.0]));
        }
        let e = &mut sums[l];
        e.0 += 1.0;
        e.1[0] += f64::from(x) + 0.5;
        e.1[1] += f64::from(y) + 0.5;
    }
    for e in &mut sums {
        if e.0 > 0.0 {
            e.1 = [e.1[0] / e.0, e.1[1] / e.0];
        }
    }
    sums
}

/// Gives the expected boxes on no blob (`blob_of_member` 0: moved since last seen) to a blob
/// that already has members: the nearest whose centroid is within
/// [`SplitConfig::moved_reach_lengths`] of the box's lengths and whose area beyond its
/// members' is between a half and one and a half of the box's. Which members moved, in
/// `expected`'s order.
fn assign_moved(
    labels: &image::ImageBuffer<image::Luma<u32>, Vec<u32>>,
    expected: &[ExpectedBox],
    blob_of_member: &mut [u32],
    cfg: &SplitConfig,
) -> Vec<bool> {
    let mut moved = vec![false; expected.len()];
    if cfg.moved_reach_lengths <= 0.0 || !blob_of_member.contains(&0) {
        return moved;
    }
    let stats = blob_stats(labels);
    let area = |e: &ExpectedBox| e.size_px[0] * e.size_px[1];
    for k in 0..expected.len() {
        if blob_of_member[k] != 0 {
            continue;
        }
        let e = &expected[k];
        let reach = cfg.moved_reach_lengths * e.size_px[0];
        let mut best: Option<(f64, u32)> = None;
        for (b, (count, c)) in stats.iter().enumerate() {
            let b = b as u32;
            if b == 0 || !blob_of_member.contains(&b) {
                continue;
            }
            let members: f64 = expected
                .iter()
                .zip(blob_of_member.iter())
                .filter(|(_, m)| **m == b)
                .map(|(o, _)| area(o))
                .sum();
            let excess = count - members;
            let d = (c[0] - e.center_px[0]).hypot(c[1] - e.center_px[1]);
            if excess >= 0.5 * area(e)
                && excess <= 1.5 * area(e)
                && d <= reach
                && best.is_none_or(|(bd, _)| d < bd)
            {
                best = Some((d, b));
            }
        }
        if let Some((_, b)) = best {
            blob_of_member[k] = b;
            moved[k] = true;
        }
    }
    moved
}

/// A detection and, for a split's, its label and the sides seen.
type Placed = (Detection, Option<(usize, [bool; 4])>);

/// Edge points farther than this from the fitted side are not the side's, pixels.
const SIDE_REACH_PX: f64 = 2.0;

/// Measures `fit`'s sides on `img` (see the module docs) and settles its pose and extents:
/// the rectangle and which sides were seen.
fn settle(
    img: &GrayImage,
    on_top: &impl Fn([f64; 2]) -> bool,
    fit: Rect5,
    threshold: f64,
    cfg: &IdentifyConfig,
) -> (ImageRect, [bool; 4], [crate::identify::SideEdges; 4]) {
    let mut r = fit;
    let mut seen = [false; 4];
    let mut sides: [crate::identify::SideEdges; 4] = Default::default();
    let mut scratch = SideScratch::default();
    for _ in 0..2 {
        let rect = r.image_rect();
        sides = measure_sides(img, &rect, threshold, cfg, &mut scratch);
        let (e1, e2) = rect.axes();
        let half = [rect.length_px / 2.0, rect.breadth_px / 2.0];
        let c = rect.center_px;
        let mut theta_sum = (0.0, 0.0);
        for (k, side) in sides.iter_mut().enumerate() {
            let n = side.normal;
            let half_n = half[k % 2];
            let half_t = half[1 - k % 2];
            side.bottom_px.clear();
            side.top_px.retain(|q| {
                let d = (q[0] - c[0]) * n[0] + (q[1] - c[1]) * n[1] - half_n;
                let beyond = |s: f64| on_top([q[0] + s * n[0], q[1] + s * n[1]]);
                d.abs() <= SIDE_REACH_PX && !beyond(2.0) && !beyond(3.5)
            });
            // The sample count measure_sides takes along a side.
            let samples = crate::identify::lines_along(half_t);
            seen[k] = side.top_px.len() >= 4 && side.top_px.len() * 10 >= samples * 3;
            if !seen[k] {
                continue;
            }
            if let Some((_, dir)) = fit_line(&side.top_px) {
                // Sides 0 and 2 run along e2, sides 1 and 3 along e1.
                let along = if k % 2 == 0 { e2 } else { e1 };
                let cross = along[0] * dir[1] - along[1] * dir[0];
                let dot = along[0] * dir[0] + along[1] * dir[1];
                let dev = wrap_half_pi(cross.atan2(dot));
                let w = side.top_px.len() as f64;
                theta_sum = (theta_sum.0 + w * dev, theta_sum.1 + w);
            }
        }
        let th = if theta_sum.1 > 0.0 {
            rect.theta_rad + theta_sum.0 / theta_sum.1
        } else {
            rect.theta_rad
        };
        let (s, co) = th.sin_cos();
        let axes = [[co, s], [-s, co]];
        let offset = |k: usize| -> f64 {
            let sgn = if k < 2 { 1.0 } else { -1.0 };
            let a = axes[k % 2];
            let pts = &sides[k].top_px;
            let m = pts.len() as f64;
            pts.iter()
                .map(|q| sgn * ((q[0] - c[0]) * a[0] + (q[1] - c[1]) * a[1]))
                .sum::<f64>()
                / m
        };
        let known = fit.ext;
        let mut centre = c;
        let mut ext = known;
        for axis in 0..2 {
            let (plus, minus) = (axis, axis + 2);
            let (shift, e) = match (seen[plus], seen[minus]) {
                (true, true) => {
                    let (op, om) = (offset(plus), offset(minus));
                    ((op - om) / 2.0, op + om)
                }
                (true, false) => (offset(plus) - known[axis] / 2.0, known[axis]),
                (false, true) => (known[axis] / 2.0 - offset(minus), known[axis]),
                (false, false) => (0.0, known[axis]),
            };
            // A measurement far from the fit is not trusted: the known size where it is.
            if shift.abs() <= 3.0 && (e - known[axis]).abs() <= 4.0 {
                centre = [
                    centre[0] + shift * axes[axis][0],
                    centre[1] + shift * axes[axis][1],
                ];
                ext[axis] = e;
            }
        }
        r = Rect5 { c: centre, th, ext };
    }
    (r.image_rect(), seen, sides)
}

/// The blob `blob` of `labels` as a fit's window (4 px around it) and its own rectangle; `None`
/// when it reaches the border, lies by the arm's `marker_px`, or has an area nearer the largest
/// member's than the members' summed area.
fn blob_window(
    labels: &image::ImageBuffer<image::Luma<u32>, Vec<u32>>,
    blob: u32,
    members: &[ExpectedBox],
    marker_px: Option<[f64; 2]>,
    icfg: &IdentifyConfig,
) -> Option<(Window, ImageRect)> {
    let (w, h) = labels.dimensions();
    // The blob's pixels and window.
    let (mut x0, mut y0, mut x1, mut y1) = (u32::MAX, u32::MAX, 0, 0);
    let mut area = 0usize;
    let mut pts: Vec<[f64; 2]> = Vec::new();
    for (x, y, l) in labels.enumerate_pixels() {
        if l[0] == blob {
            area += 1;
            (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
            pts.push([f64::from(x) + 0.5, f64::from(y) + 0.5]);
        }
    }
    let margin = f64::from(x0.min(y0))
        .min(f64::from(w - 1 - x1))
        .min(f64::from(h - 1 - y1));
    if margin < icfg.border_margin_px {
        return None;
    }
    if let Some(m) = marker_px {
        let grow = icfg.arm_margin_px;
        if m[0] >= f64::from(x0) - grow
            && m[0] <= f64::from(x1 + 1) + grow
            && m[1] >= f64::from(y0) - grow
            && m[1] <= f64::from(y1 + 1) + grow
        {
            return None;
        }
    }
    let area = area as f64;
    let sizes: Vec<f64> = members
        .iter()
        .map(|m| m.size_px[0] * m.size_px[1])
        .collect();
    let sum: f64 = sizes.iter().sum();
    let largest = sizes.iter().copied().fold(0.0, f64::max);
    if (area - sum).abs() >= (area - largest).abs() {
        return None;
    }
    let blob_rect = min_area_rect(&pts)?;
    let pad = 4i64;
    let (wx0, wy0) = (i64::from(x0) - pad, i64::from(y0) - pad);
    let (ww, wh) = (
        (i64::from(x1) + pad - wx0 + 1) as usize,
        (i64::from(y1) + pad - wy0 + 1) as usize,
    );
    let mut win = Window {
        x0: wx0,
        y0: wy0,
        w: ww,
        h: wh,
        mask: vec![0; ww * wh],
        area,
    };
    for j in 0..wh {
        for i in 0..ww {
            let (x, y) = (wx0 + i as i64, wy0 + j as i64);
            if x >= 0
                && y >= 0
                && x < i64::from(w)
                && y < i64::from(h)
                && labels.get_pixel(x as u32, y as u32)[0] == blob
            {
                win.mask[j * ww + i] = 1;
            }
        }
    }
    Some((win, blob_rect))
}

/// The members' rectangles fitted into `win` (see the module docs) and the fit's cost.
fn fit_members(
    win: &Window,
    blob_rect: &ImageRect,
    members: &[ExpectedBox],
    moved: &[bool],
) -> (f64, Vec<Rect5>) {
    // Each start searched coarsely, the best one finely.
    let mut best: Option<(f64, Vec<Rect5>)> = None;
    for mut rects in initial_placements(win, blob_rect, members, moved) {
        let c = optimise(win, &mut rects, 3.0, 0.5);
        if best.as_ref().is_none_or(|(b, _)| c < *b) {
            best = Some((c, rects));
        }
    }
    let (_, mut rects) = best.unwrap_or_default();
    let cost = optimise(win, &mut rects, 0.5, 0.03);
    (cost, rects)
}

/// Whether any blob may need a split, from the detections alone (labelling the mask costs
/// more): an expected centre on no detection, two on one, or a detection from identification's
/// own split.
fn worth_a_look(id: &Identification, expected: &[ExpectedBox]) -> bool {
    let mut on = vec![0usize; id.detections.len()];
    for e in expected {
        let mut found = false;
        for (n, d) in on.iter_mut().zip(&id.detections) {
            if d.rect.contains(e.center_px, 2.0) {
                *n += 1;
                found = true;
            }
        }
        if !found {
            return true;
        }
    }
    on.iter().any(|&n| n >= 2) || id.detections.iter().any(|d| d.split)
}

/// Splits the blobs of `id` that hold more `expected` boxes than detections (see the module
/// docs), replacing their detections; the boxes that came from splits, by index into the
/// (re-sorted) `id.detections`.
///
/// # Real-time
/// Allocates (the mask's labels, the fit's windows); for the perception node, not a control
/// loop.
pub fn separate(
    img: &GrayImage,
    id: &mut Identification,
    expected: &[ExpectedBox],
    icfg: &IdentifyConfig,
    cfg: &SplitConfig,
) -> Vec<SplitBox> {
    if !cfg.enabled
        || expected.len() < 2
        || img.width() == 0
        || img.height() == 0
        || !worth_a_look(id, expected)
    {
        return Vec::new();
    }
    let img = &bright_on_dark(img, icfg.polarity);
    let level = id.threshold;
    let mask =
        imageproc::contrast::threshold(img, level, imageproc::contrast::ThresholdType::Binary);
    let labels = connected_components(&mask, Connectivity::Eight, image::Luma([0u8]));
    let (w, h) = labels.dimensions();
    let label_at = |p: [f64; 2], reach: f64| -> u32 {
        let r = reach.max(0.0).ceil() as i64;
        let (px, py) = (p[0].floor() as i64, p[1].floor() as i64);
        let mut best = (f64::INFINITY, 0u32);
        for dy in -r..=r {
            for dx in -r..=r {
                let (x, y) = (px + dx, py + dy);
                if x < 0 || y < 0 || x >= i64::from(w) || y >= i64::from(h) {
                    continue;
                }
                let l = labels.get_pixel(x as u32, y as u32)[0];
                let d = (dx as f64).hypot(dy as f64);
                if l != 0 && d <= reach.max(0.0) + 1e-9 && d < best.0 {
                    best = (d, l);
                }
            }
        }
        best.1
    };
    let mut blob_of_member: Vec<u32> = expected
        .iter()
        .map(|e| label_at(e.center_px, cfg.member_reach_px))
        .collect();
    let moved = assign_moved(&labels, expected, &mut blob_of_member, cfg);
    let mut blobs: Vec<u32> = blob_of_member.iter().copied().filter(|&b| b != 0).collect();
    blobs.sort_unstable();
    blobs.dedup();
    let blob_of_det: Vec<u32> = id
        .detections
        .iter()
        .map(|d| label_at(d.coarse.center_px, 1.5))
        .collect();
    let on_top = |p: [f64; 2]| -> bool {
        let (x, y) = (p[0].floor(), p[1].floor());
        x >= 0.0
            && y >= 0.0
            && x < f64::from(w)
            && y < f64::from(h)
            && labels.get_pixel(x as u32, y as u32)[0] != 0
    };
    let mut new_dets: Vec<Placed> = Vec::new();
    let mut replaced = vec![false; id.detections.len()];
    for blob in blobs {
        let (members, member_moved): (Vec<ExpectedBox>, Vec<bool>) = expected
            .iter()
            .zip(&blob_of_member)
            .zip(&moved)
            .filter(|((_, b), _)| **b == blob)
            .map(|((e, _), m)| (*e, *m))
            .unzip();
        let dets: Vec<usize> = (0..id.detections.len())
            .filter(|&k| blob_of_det[k] == blob)
            .collect();
        // Identification's own split (of a merged contour, by erosion) guessed the parts'
        // shapes from the mask; boxes of known sizes fit it better.
        let resplit = dets.len() == members.len()
            && dets.iter().all(|&k| id.detections[k].split)
            && members.iter().all(|m| m.size_known);
        if members.len() < 2 || (dets.len() >= members.len() && !resplit) {
            continue;
        }
        let Some((win, blob_rect)) = blob_window(&labels, blob, &members, id.marker_px, icfg)
        else {
            continue;
        };
        let (cost, rects) = fit_members(&win, &blob_rect, &members, &member_moved);
        if cost > cfg.max_mismatch * win.area {
            continue;
        }
        for &k in &dets {
            replaced[k] = true;
        }
        id.rejections.push(Rejection {
            center_px: blob_rect.center_px,
            reason: RejectReason::Touching {
                boxes: members.len(),
            },
        });
        for (m, fit) in members.iter().zip(rects) {
            let (rect, seen, sides) = settle(img, &on_top, fit, f64::from(level), icfg);
            new_dets.push((
                Detection {
                    rect,
                    coarse: fit.image_rect(),
                    contour_points: 0,
                    area_ratio: 1.0 - cost / win.area,
                    split: true,
                    sides,
                },
                Some((m.label, seen)),
            ));
        }
    }
    if new_dets.is_empty() {
        return Vec::new();
    }
    let old = std::mem::take(&mut id.detections);
    let mut all: Vec<Placed> = old
        .into_iter()
        .zip(replaced)
        .filter(|(_, r)| !r)
        .map(|(d, _)| (d, None))
        .collect();
    all.extend(new_dets);
    all.sort_by(|a, b| a.0.rect.center_px[0].total_cmp(&b.0.rect.center_px[0]));
    let mut out = Vec::new();
    for (k, (d, info)) in all.into_iter().enumerate() {
        if let Some((label, sides_seen)) = info {
            out.push(SplitBox {
                detection: k,
                label,
                sides_seen,
            });
        }
        id.detections.push(d);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A synthetic frame: table 70, top faces 215, each rectangle's edge anti-aliased.
    fn draw(rects: &[ImageRect], w: u32, h: u32) -> GrayImage {
        GrayImage::from_fn(w, h, |x, y| {
            let p = [f64::from(x) + 0.5, f64::from(y) + 0.5];
            let mut cov: f64 = 0.0;
            for r in rects {
                let (e1, e2) = r.axes();
                let d = [p[0] - r.center_px[0], p[1] - r.center_px[1]];
                let s = (d[0] * e1[0] + d[1] * e1[1]).abs() - r.length_px / 2.0;
                let t = (d[0] * e2[0] + d[1] * e2[1]).abs() - r.breadth_px / 2.0;
                cov = cov.max((0.5 - s.max(t)).clamp(0.0, 1.0));
            }
            image::Luma([(70.0 + 145.0 * cov).round() as u8])
        })
    }

    fn rect(c: [f64; 2], th_deg: f64, l: f64, b: f64) -> ImageRect {
        ImageRect {
            center_px: c,
            theta_rad: th_deg.to_radians(),
            length_px: l,
            breadth_px: b,
        }
    }

    fn expected(label: usize, c: [f64; 2], size: [f64; 2]) -> ExpectedBox {
        ExpectedBox {
            label,
            center_px: c,
            theta_rad: None,
            size_px: size,
            size_known: true,
        }
    }

    fn no_marker() -> IdentifyConfig {
        IdentifyConfig {
            marker: None,
            ..IdentifyConfig::default()
        }
    }

    #[test]
    fn two_squares_of_a_rectangle_are_two_boxes() {
        // Two 36 x 23 px tops face to face (no gap) at 15 degrees: one 36 x 46 px blob.
        let th = 15f64.to_radians();
        let (s, c) = th.sin_cos();
        let e2 = [-s, c];
        let truth = [
            rect(
                [200.0 - 11.5 * e2[0], 150.0 - 11.5 * e2[1]],
                15.0,
                36.0,
                23.0,
            ),
            rect(
                [200.0 + 11.5 * e2[0], 150.0 + 11.5 * e2[1]],
                15.0,
                36.0,
                23.0,
            ),
        ];
        let img = draw(&truth, 400, 300);
        let cfg = no_marker();
        let mut id = crate::identify::identify_image(&img, &cfg).unwrap_or_default();
        assert_eq!(id.detections.len(), 1, "{:?}", id.rejections);
        // Rough positions 4 px off.
        let exp = [
            expected(0, [203.0, 139.0], [36.0, 23.0]),
            expected(1, [198.0, 162.0], [36.0, 23.0]),
        ];
        let split = separate(&img, &mut id, &exp, &cfg, &SplitConfig::default());
        assert_eq!(split.len(), 2);
        assert_eq!(id.detections.len(), 2);
        for t in &truth {
            let d = id
                .detections
                .iter()
                .map(|d| d.rect)
                .min_by(|a, b| {
                    let da =
                        (a.center_px[0] - t.center_px[0]).hypot(a.center_px[1] - t.center_px[1]);
                    let db =
                        (b.center_px[0] - t.center_px[0]).hypot(b.center_px[1] - t.center_px[1]);
                    da.total_cmp(&db)
                })
                .unwrap_or(*t);
            let pos = (d.center_px[0] - t.center_px[0]).hypot(d.center_px[1] - t.center_px[1]);
            let ang = wrap_half_pi(d.theta_rad - t.theta_rad).abs();
            assert!(pos < 0.3, "{d:?} vs {t:?}");
            assert!(ang < 0.5f64.to_radians(), "{d:?} vs {t:?}");
            assert!((d.length_px - 36.0).abs() < 0.5 && (d.breadth_px - 23.0).abs() < 0.5);
        }
        for s in &split {
            // The side against the neighbour is not seen, the other three are.
            assert_eq!(s.sides_seen.iter().filter(|v| **v).count(), 3, "{s:?}");
        }
    }

    /// The geometry of two boxes after a push (both at -50 degrees): a 31 x 28 px box pushed
    /// 40 px along a 54 x 36 px neighbour's side, against it, until it overhangs the
    /// neighbour's end by more than half its length. `a_at` is where the small one was last
    /// seen.
    fn pushed_against_a_corner(a_at: [f64; 2]) -> ([ImageRect; 2], [ExpectedBox; 2]) {
        let th = -50f64.to_radians();
        let (s, c) = th.sin_cos();
        let body = |x: f64, y: f64| [200.0 + x * c - y * s, 150.0 + x * s + y * c];
        let truth = [rect(body(0.0, 0.0), -50.0, 54.0, 36.0), {
            // The small box's side on the big one's +e2 side, overhanging its end by 19 px.
            rect(body(31.0, 18.0 + 14.0), -50.0, 31.0, 28.0)
        }];
        let mut big = expected(0, body(1.0, -1.0), [54.0, 36.0]);
        big.theta_rad = Some(th);
        let mut small = expected(1, a_at, [31.0, 28.0]);
        small.theta_rad = Some(th + 0.1);
        (truth, [big, small])
    }

    /// Where [`pushed_against_a_corner`]'s small box was last seen: 40 px back along the big
    /// box's side, on bare table now.
    fn seen_back_along_the_side() -> [f64; 2] {
        let th = -50f64.to_radians();
        [
            200.0 - 9.0 * th.cos() - 33.0 * th.sin(),
            150.0 - 9.0 * th.sin() + 33.0 * th.cos(),
        ]
    }

    #[test]
    fn a_box_pushed_against_a_neighbour_from_beyond_the_reach_is_split_out() {
        let (truth, exp) = pushed_against_a_corner(seen_back_along_the_side());
        let img = draw(&truth, 400, 300);
        let cfg = no_marker();
        let mut id = crate::identify::identify_image(&img, &cfg).unwrap_or_default();
        let found_alone = id.detections.len();
        let split = separate(&img, &mut id, &exp, &cfg, &SplitConfig::default());
        assert_eq!(split.len(), 2, "{found_alone} alone; {:?}", id.rejections);
        for s in &split {
            let d = id.detections[s.detection].rect;
            let t = truth[s.label];
            let pos = (d.center_px[0] - t.center_px[0]).hypot(d.center_px[1] - t.center_px[1]);
            let ang = wrap_half_pi(d.theta_rad - t.theta_rad).abs();
            assert!(pos < 0.5, "label {}: {d:?} vs {t:?}", s.label);
            assert!(ang < 1f64.to_radians(), "label {}: {d:?} vs {t:?}", s.label);
        }
        // Without the moved box's search it stays lost: the blob is one member's.
        let mut id = crate::identify::identify_image(&img, &cfg).unwrap_or_default();
        let off = SplitConfig {
            moved_reach_lengths: 0.0,
            ..SplitConfig::default()
        };
        assert!(separate(&img, &mut id, &exp, &cfg, &off).is_empty());
    }

    #[test]
    fn a_moved_box_joins_no_blob_its_size_does_not_fill_or_beyond_its_reach() {
        let (truth, exp) = pushed_against_a_corner(seen_back_along_the_side());
        let img = draw(&truth, 400, 300);
        let cfg = no_marker();
        // A box of twice the area was expected: the blob's leftover is not it.
        let mut big_small = exp;
        big_small[1].size_px = [44.0, 40.0];
        let mut id = crate::identify::identify_image(&img, &cfg).unwrap_or_default();
        assert!(separate(&img, &mut id, &big_small, &cfg, &SplitConfig::default()).is_empty());
        // Last seen farther than four of its lengths away.
        let (_, far) = pushed_against_a_corner([200.0 + 140.0, 150.0 - 120.0]);
        let mut id = crate::identify::identify_image(&img, &cfg).unwrap_or_default();
        assert!(separate(&img, &mut id, &far, &cfg, &SplitConfig::default()).is_empty());
    }

    #[test]
    fn one_box_the_size_of_one_member_is_not_split() {
        // A 46 x 36 px top; a small box's last position lies on it too.
        let img = draw(&[rect([200.0, 150.0], 0.0, 46.0, 36.0)], 400, 300);
        let cfg = no_marker();
        let mut id = crate::identify::identify_image(&img, &cfg).unwrap_or_default();
        let before = id.clone();
        let exp = [
            expected(0, [200.0, 150.0], [46.0, 36.0]),
            expected(1, [210.0, 140.0], [12.0, 10.0]),
        ];
        let split = separate(&img, &mut id, &exp, &cfg, &SplitConfig::default());
        assert!(split.is_empty());
        assert_eq!(id, before);
    }

    #[test]
    fn a_blob_the_members_do_not_explain_stays_as_it_was() {
        // Two 36 x 23 members expected on an 80 x 18 blob of about their summed area: no
        // placement of them fits it.
        let img = draw(&[rect([200.0, 150.0], 0.0, 80.0, 18.0)], 400, 300);
        let cfg = no_marker();
        let mut id = crate::identify::identify_image(&img, &cfg).unwrap_or_default();
        let before = id.clone();
        let exp = [
            expected(0, [185.0, 150.0], [36.0, 23.0]),
            expected(1, [215.0, 150.0], [36.0, 23.0]),
        ];
        assert!(separate(&img, &mut id, &exp, &cfg, &SplitConfig::default()).is_empty());
        assert_eq!(id, before);
    }
}
