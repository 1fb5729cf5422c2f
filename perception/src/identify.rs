//! Box identification in a grey image, the paper's pipeline (section II.B): threshold, Canny,
//! contours, the contour filters (point count, length and breadth minimums), the minimum-area
//! rotated rectangle and the contour-area / rectangle-area ratio filter.
//!
//! Beyond the paper, and after its filters: a candidate that holds two or more separate blobs of
//! the threshold mask (edge linking merged neighbours) is split into one candidate per blob;
//! candidates touching the image border or the arm's marker are rejected with the reason; and
//! each kept rectangle's four sides are located to a fraction of a pixel on the grey image
//! (mid-level crossings along the side normals), which also measures the side faces that
//! perspective shows beyond each top edge (for [`crate::model3d`]).
//!
//! imageproc provides the threshold, Canny, the contour tracer (Suzuki-Abe), the convex hull,
//! the contour area and the connected components. The rotating-calipers rectangle is our own:
//! imageproc 0.27's `min_area_rect` rounds the corners to whole pixels.
//!
//! # Frames
//! Image coordinates: continuous pixels, pixel `(i, j)` centred at `(i + 0.5, j + 0.5)`, `u`
//! right, `v` down; `theta_rad` of an [`ImageRect`] is the angle of its length axis from `+u`
//! towards `+v`.

use std::borrow::Cow;

use image::GrayImage;
use imageproc::contours::BorderType;
use imageproc::point::Point;
use imageproc::region_labelling::Connectivity;
use serde::Serialize;

use crate::PerceptionError;
use crate::calib::{MarkerConfig, find_marker};
use crate::canny::Canny;
use crate::runs::RunLabeller;

/// Whether objects are brighter than the table or darker.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Polarity {
    /// Bright boxes on a darker table (the simulator's look).
    BrightOnDark,
    /// Dark boxes on a brighter table: the image is inverted first.
    DarkOnBright,
}

/// How the threshold of step 1 is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ThresholdMode {
    /// A fixed grey level: pixels above it are objects.
    Fixed(u8),
    /// Otsu's level of the image.
    Otsu,
}

/// The pipeline's knobs. The defaults suit the simulated camera (top faces near 215, side faces
/// 125-165, table 70) at 640 x 480.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IdentifyConfig {
    /// Object polarity.
    pub polarity: Polarity,
    /// Step 1: threshold. Default fixed 180, between the top and the side faces.
    pub threshold: ThresholdMode,
    /// Step 2: Canny's low and high thresholds (gradient magnitude). Default 50, 100.
    pub canny_low: f32,
    /// See [`IdentifyConfig::canny_low`].
    pub canny_high: f32,
    /// Step 4: a contour needs more than this many points. Default 20.
    pub min_points: usize,
    /// Step 4: minimum rectangle length, pixels. Default 12.
    pub min_length_px: f64,
    /// Step 4: minimum rectangle breadth, pixels. Default 8.
    pub min_breadth_px: f64,
    /// Step 5: minimum contour-area / rectangle-area ratio. Default 0.85.
    pub min_area_ratio: f64,
    /// A rectangle with a corner closer than this to the image border is rejected. Default 2.
    pub border_margin_px: f64,
    /// A rectangle this close to the arm's marker is rejected (the arm occludes it). Default 8.
    pub arm_margin_px: f64,
    /// Look for the arm's marker (and reject boxes next to it). Default on.
    pub marker: Option<MarkerConfig>,
    /// Locate the sides to a fraction of a pixel and measure the side faces. Default on.
    pub refine: bool,
    /// How far beyond a top edge to look for the side face's outer edge, pixels. Default 25.
    pub side_search_px: f64,
    /// Minimum grey difference between a side face and the table for the side to count as seen.
    /// Default 25.
    pub side_min_contrast: f64,
    /// Run steps 2 and 3 on windows around the threshold's blobs instead of the whole frame.
    /// The result is the same (a window reaches [`ROI_MARGIN_PX`] beyond its blobs, more than
    /// Canny's support, and blobs whose windows would overlap share one); only the time differs.
    /// Default on.
    pub blob_windows: bool,
}

/// How far a blob window reaches beyond the blobs in it, pixels: more than Canny's Gaussian
/// (sigma 1.4, radius 5), Sobel and non-maximum support together.
pub const ROI_MARGIN_PX: u32 = 10;

impl Default for IdentifyConfig {
    fn default() -> Self {
        Self {
            polarity: Polarity::BrightOnDark,
            threshold: ThresholdMode::Fixed(180),
            canny_low: 50.0,
            canny_high: 100.0,
            min_points: 20,
            min_length_px: 12.0,
            min_breadth_px: 8.0,
            min_area_ratio: 0.85,
            border_margin_px: 2.0,
            arm_margin_px: 8.0,
            marker: Some(MarkerConfig::default()),
            refine: true,
            side_search_px: 25.0,
            side_min_contrast: 25.0,
            blob_windows: true,
        }
    }
}

impl IdentifyConfig {
    /// Checks the ranges.
    ///
    /// # Errors
    /// [`PerceptionError::BadConfig`] naming the first bad field.
    pub fn validate(&self) -> Result<(), PerceptionError> {
        let bad = |field, value: f64, why| Err(PerceptionError::BadConfig { field, value, why });
        // A low threshold of zero would keep every pixel of a blob as an edge candidate.
        if !(self.canny_low.is_finite()
            && self.canny_low > 0.0
            && self.canny_high >= self.canny_low)
        {
            return bad(
                "canny_low",
                f64::from(self.canny_low),
                "0 < canny_low <= canny_high",
            );
        }
        if !(self.min_area_ratio.is_finite() && (0.0..=1.0).contains(&self.min_area_ratio)) {
            return bad("min_area_ratio", self.min_area_ratio, "in [0, 1]");
        }
        for (field, v) in [
            ("min_length_px", self.min_length_px),
            ("min_breadth_px", self.min_breadth_px),
            ("border_margin_px", self.border_margin_px),
            ("arm_margin_px", self.arm_margin_px),
            ("side_search_px", self.side_search_px),
            ("side_min_contrast", self.side_min_contrast),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(field, v, "finite and not negative");
            }
        }
        if self.side_search_px > 500.0 {
            return bad("side_search_px", self.side_search_px, "at most 500");
        }
        Ok(())
    }
}

/// A rotated rectangle in the image.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ImageRect {
    /// Centre, pixels.
    pub center_px: [f64; 2],
    /// Angle of the length axis from `+u` towards `+v`, in `(-pi/2, pi/2]`.
    pub theta_rad: f64,
    /// Length (the longer side), pixels.
    pub length_px: f64,
    /// Breadth, pixels.
    pub breadth_px: f64,
}

impl ImageRect {
    /// Unit length axis and breadth axis.
    #[must_use]
    pub fn axes(&self) -> ([f64; 2], [f64; 2]) {
        let (s, c) = self.theta_rad.sin_cos();
        ([c, s], [-s, c])
    }

    /// Corners: `c + a e1 + b e2`, `c - a e1 + b e2`, `c - a e1 - b e2`, `c + a e1 - b e2`.
    #[must_use]
    pub fn corners(&self) -> [[f64; 2]; 4] {
        let (e1, e2) = self.axes();
        let (a, b) = (self.length_px / 2.0, self.breadth_px / 2.0);
        let c = self.center_px;
        let p = |sa: f64, sb: f64| {
            [
                c[0] + sa * a * e1[0] + sb * b * e2[0],
                c[1] + sa * a * e1[1] + sb * b * e2[1],
            ]
        };
        [p(1.0, 1.0), p(-1.0, 1.0), p(-1.0, -1.0), p(1.0, -1.0)]
    }

    /// Whether `p` lies inside the rectangle grown by `margin` on every side.
    #[must_use]
    pub fn contains(&self, p: [f64; 2], margin: f64) -> bool {
        let (e1, e2) = self.axes();
        let d = [p[0] - self.center_px[0], p[1] - self.center_px[1]];
        (d[0] * e1[0] + d[1] * e1[1]).abs() <= self.length_px / 2.0 + margin
            && (d[0] * e2[0] + d[1] * e2[1]).abs() <= self.breadth_px / 2.0 + margin
    }

    fn from_frame(center: [f64; 2], dir: [f64; 2], ext1: f64, ext2: f64) -> Self {
        let (mut theta, mut l, mut b) = (dir[1].atan2(dir[0]), ext1, ext2);
        if b > l {
            std::mem::swap(&mut l, &mut b);
            theta += std::f64::consts::FRAC_PI_2;
        }
        Self {
            center_px: center,
            theta_rad: wrap_half_pi(theta),
            length_px: l,
            breadth_px: b,
        }
    }
}

/// Wraps an angle into `(-pi/2, pi/2]` (a rectangle's symmetry).
#[must_use]
pub fn wrap_half_pi(a: f64) -> f64 {
    let pi = std::f64::consts::PI;
    let mut t = a.rem_euclid(pi);
    if t > pi / 2.0 {
        t -= pi;
    }
    t
}

/// The minimum-area rectangle around points (rotating calipers over the convex hull), without
/// rounding. `None` for fewer than 3 distinct points.
#[must_use]
pub fn min_area_rect(points: &[[f64; 2]]) -> Option<ImageRect> {
    let hull = convex_hull(points);
    if hull.len() < 3 {
        return None;
    }
    let mut best: Option<(f64, ImageRect)> = None;
    for i in 0..hull.len() {
        let a = hull[i];
        let b = hull[(i + 1) % hull.len()];
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let n = dx.hypot(dy);
        if n < 1e-12 {
            continue;
        }
        let e1 = [dx / n, dy / n];
        let e2 = [-e1[1], e1[0]];
        let (mut lo1, mut hi1, mut lo2, mut hi2) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for p in &hull {
            let s = p[0] * e1[0] + p[1] * e1[1];
            let t = p[0] * e2[0] + p[1] * e2[1];
            lo1 = lo1.min(s);
            hi1 = hi1.max(s);
            lo2 = lo2.min(t);
            hi2 = hi2.max(t);
        }
        let area = (hi1 - lo1) * (hi2 - lo2);
        if best.as_ref().is_none_or(|(ba, _)| area < *ba) {
            let (ms, mt) = ((lo1 + hi1) / 2.0, (lo2 + hi2) / 2.0);
            let c = [ms * e1[0] + mt * e2[0], ms * e1[1] + mt * e2[1]];
            best = Some((area, ImageRect::from_frame(c, e1, hi1 - lo1, hi2 - lo2)));
        }
    }
    best.map(|(_, r)| r)
}

/// `img` with the boxes bright on a dark table, as the threshold and the edge search take it:
/// itself, or its inverted copy.
pub(crate) fn bright_on_dark(img: &GrayImage, polarity: Polarity) -> Cow<'_, GrayImage> {
    match polarity {
        Polarity::BrightOnDark => Cow::Borrowed(img),
        Polarity::DarkOnBright => {
            let mut i = img.clone();
            image::imageops::invert(&mut i);
            Cow::Owned(i)
        }
    }
}

/// Andrew's monotone chain; counter-clockwise, no collinear points.
fn convex_hull(points: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let mut p: Vec<[f64; 2]> = points
        .iter()
        .copied()
        .filter(|q| q[0].is_finite() && q[1].is_finite())
        .collect();
    p.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    p.dedup();
    if p.len() < 3 {
        return p;
    }
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let mut h: Vec<[f64; 2]> = Vec::with_capacity(2 * p.len());
    for &q in &p {
        while h.len() >= 2 && cross(h[h.len() - 2], h[h.len() - 1], q) <= 0.0 {
            h.pop();
        }
        h.push(q);
    }
    let lower = h.len() + 1;
    for &q in p.iter().rev().skip(1) {
        while h.len() >= lower && cross(h[h.len() - 2], h[h.len() - 1], q) <= 0.0 {
            h.pop();
        }
        h.push(q);
    }
    h.pop();
    h
}

/// What was measured along one side of a rectangle: points on the top edge and, when a side face
/// shows beyond it, on that face's outer (bottom) edge.
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct SideEdges {
    /// Outward unit normal of the side in the image.
    pub normal: [f64; 2],
    /// Points of the top face's edge, pixels.
    pub top_px: Vec<[f64; 2]>,
    /// Points of the side face's outer edge, pixels (empty when no side face is seen).
    pub bottom_px: Vec<[f64; 2]>,
}

/// One identified box in the image.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Detection {
    /// The rectangle (refined to sub-pixel when [`IdentifyConfig::refine`]).
    pub rect: ImageRect,
    /// The rectangle of step 5, before refinement.
    pub coarse: ImageRect,
    /// Contour points (step 4).
    pub contour_points: usize,
    /// Contour area / rectangle area (step 5).
    pub area_ratio: f64,
    /// True when the candidate came from splitting a merged contour, or a blob of touching boxes
    /// ([`crate::split`]).
    pub split: bool,
    /// Per side of the coarse rectangle (`+e1, +e2, -e1, -e2` of its axes): the measured edges,
    /// each with its outward normal.
    pub sides: [SideEdges; 4],
}

/// Why a candidate was not kept.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "reason", rename_all = "snake_case")]
#[non_exhaustive]
pub enum RejectReason {
    /// Step 4: too few contour points.
    TooFewPoints {
        /// Points of the contour.
        points: usize,
    },
    /// Step 4: rectangle shorter or narrower than the minimums.
    TooSmall {
        /// Length, pixels.
        length_px: f64,
        /// Breadth, pixels.
        breadth_px: f64,
    },
    /// Step 5: contour area / rectangle area at or below the minimum (not a rectangle).
    NotRectangular {
        /// The ratio.
        area_ratio: f64,
    },
    /// The rectangle reaches the image border: the box may be cut off.
    TouchesBorder,
    /// The arm's marker is on or next to the rectangle: the arm may occlude the box.
    ArmInView,
    /// The contour held several blobs (boxes touching through their edges); it was split and its
    /// parts were examined on their own.
    Merged {
        /// Number of blobs.
        blobs: usize,
    },
    /// The blob held boxes that touch; its detections were replaced by the known boxes fitted
    /// into it ([`crate::split`]).
    Touching {
        /// Number of boxes fitted.
        boxes: usize,
    },
}

/// A candidate that was not kept, and why.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Rejection {
    /// Where, pixels (the candidate rectangle's centre).
    pub center_px: [f64; 2],
    /// Why.
    #[serde(flatten)]
    pub reason: RejectReason,
}

/// The result of [`identify`].
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct Identification {
    /// Boxes kept, left to right by centre.
    pub detections: Vec<Detection>,
    /// Candidates dropped, with reasons.
    pub rejections: Vec<Rejection>,
    /// The arm's marker, when found.
    pub marker_px: Option<[f64; 2]>,
    /// The threshold level used in step 1.
    pub threshold: u8,
}

/// Wraps a frame as an image, checking its size.
///
/// # Errors
/// [`PerceptionError::BadFrame`] when the buffer does not hold `width * height` bytes or a side is
/// zero.
pub fn frame_to_image(frame: &slp_hal::GrayFrame) -> Result<GrayImage, PerceptionError> {
    let expected = frame.width_px as usize * frame.height_px as usize;
    let bad = || PerceptionError::BadFrame {
        width_px: frame.width_px,
        height_px: frame.height_px,
        len: frame.pixels.len(),
        expected: expected.max(1),
    };
    if expected == 0 || frame.pixels.len() != expected {
        return Err(bad());
    }
    GrayImage::from_raw(frame.width_px, frame.height_px, frame.pixels.clone()).ok_or_else(bad)
}

/// Runs the pipeline on `frame`.
///
/// Allocates its buffers on each call; a caller identifying frame after frame keeps an
/// [`Identifier`] instead.
///
/// # Errors
/// [`PerceptionError::BadFrame`] for a malformed frame, [`PerceptionError::BadConfig`] for a bad
/// `cfg`. A frame with nothing in it gives an empty [`Identification`], not an error.
pub fn identify(
    frame: &slp_hal::GrayFrame,
    cfg: &IdentifyConfig,
) -> Result<Identification, PerceptionError> {
    let mut out = Identification::default();
    Identifier::new().identify_into(frame, cfg, &mut out)?;
    Ok(out)
}

/// [`identify`] on an image.
///
/// # Errors
/// As [`identify`].
pub fn identify_image(
    img: &GrayImage,
    cfg: &IdentifyConfig,
) -> Result<Identification, PerceptionError> {
    let mut out = Identification::default();
    Identifier::new().identify_image_into(img, cfg, &mut out)?;
    Ok(out)
}

/// The pipeline with its buffers kept between frames: the frame's copy, the threshold mask, the
/// mask's runs and blob windows, the contours and the candidates. [`identify`] and
/// [`identify_image`] are this on a fresh `Identifier`; the results are the same.
///
/// # Real-time
/// After the first frame of a size the frame's copy, the mask and the labelling allocate
/// nothing. Canny and the contour tracer (imageproc) still allocate per blob window, and the
/// detections' edge points are fresh `Vec`s.
#[derive(Debug, Clone, Default)]
pub struct Identifier {
    /// The frame, bright on dark (a copy of the frame, or its inverted copy).
    image: GrayImage,
    scratch: Scratch,
}

/// The buffers of one identification, apart from the image.
#[derive(Debug, Clone, Default)]
struct Scratch {
    mask: GrayImage,
    runs: RunLabeller,
    windows: Vec<[i64; 4]>,
    contours: Vec<imageproc::contours::Contour<i32>>,
    points: Vec<[f64; 2]>,
    candidates: Vec<Candidate>,
    canny: Canny,
    edges: GrayImage,
    sides: SideScratch,
}

impl Identifier {
    /// An identifier with empty buffers (they grow on the first frame).
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    /// [`identify`] into `out` (cleared first, its buffers reused).
    ///
    /// # Errors
    /// As [`identify`]; `out` is then empty.
    pub fn identify_into(
        &mut self,
        frame: &slp_hal::GrayFrame,
        cfg: &IdentifyConfig,
        out: &mut Identification,
    ) -> Result<(), PerceptionError> {
        clear(out);
        let expected = frame.width_px as usize * frame.height_px as usize;
        if expected == 0 || frame.pixels.len() != expected {
            return Err(PerceptionError::BadFrame {
                width_px: frame.width_px,
                height_px: frame.height_px,
                len: frame.pixels.len(),
                expected: expected.max(1),
            });
        }
        cfg.validate()?;
        copy_bright_on_dark(
            &mut self.image,
            frame.width_px,
            frame.height_px,
            &frame.pixels,
            cfg.polarity,
        );
        self.scratch.run(&self.image, cfg, out);
        Ok(())
    }

    /// [`identify_image`] into `out` (cleared first, its buffers reused).
    ///
    /// # Errors
    /// As [`identify`]; `out` is then empty.
    pub fn identify_image_into(
        &mut self,
        img: &GrayImage,
        cfg: &IdentifyConfig,
        out: &mut Identification,
    ) -> Result<(), PerceptionError> {
        clear(out);
        cfg.validate()?;
        let (w, h) = img.dimensions();
        if w == 0 || h == 0 {
            return Err(PerceptionError::BadFrame {
                width_px: w,
                height_px: h,
                len: 0,
                expected: 1,
            });
        }
        match cfg.polarity {
            Polarity::BrightOnDark => self.scratch.run(img, cfg, out),
            Polarity::DarkOnBright => {
                let n = w as usize * h as usize;
                copy_bright_on_dark(&mut self.image, w, h, &img.as_raw()[..n], cfg.polarity);
                self.scratch.run(&self.image, cfg, out);
            }
        }
        Ok(())
    }
}

fn clear(out: &mut Identification) {
    out.detections.clear();
    out.rejections.clear();
    out.marker_px = None;
    out.threshold = 0;
}

/// Copies `pixels` (`w` x `h`) into `dst`, inverted for [`Polarity::DarkOnBright`], reusing
/// `dst`'s buffer.
fn copy_bright_on_dark(dst: &mut GrayImage, w: u32, h: u32, pixels: &[u8], polarity: Polarity) {
    let mut buf = std::mem::take(dst).into_raw();
    buf.clear();
    match polarity {
        Polarity::BrightOnDark => buf.extend_from_slice(pixels),
        Polarity::DarkOnBright => buf.extend(pixels.iter().map(|&p| 255 - p)),
    }
    // The caller checked that `pixels` holds `w * h` bytes; the fallback is never taken.
    *dst = GrayImage::from_raw(w, h, buf).unwrap_or_else(|| GrayImage::new(w, h));
}

impl Scratch {
    /// The pipeline on `img` (bright on dark, not empty; `cfg` valid).
    fn run(&mut self, img: &GrayImage, cfg: &IdentifyConfig, out: &mut Identification) {
        let (w, h) = img.dimensions();
        let marker_px = cfg.marker.as_ref().and_then(|m| find_marker(img, m).ok());
        // Step 1: threshold.
        let level = match cfg.threshold {
            ThresholdMode::Fixed(t) => t,
            ThresholdMode::Otsu => imageproc::contrast::otsu_level(img),
        };
        threshold_into(&mut self.mask, img, level);
        // Step 2: Canny. Step 3: contours (outer borders of the edge curves).
        self.contours.clear();
        if cfg.blob_windows {
            self.windowed_contours(cfg);
        } else {
            self.contours_in([0, 0, w, h], cfg);
        }
        out.marker_px = marker_px;
        out.threshold = level;
        self.candidates.clear();
        let Self {
            mask,
            contours,
            points,
            candidates,
            sides,
            ..
        } = self;
        for c in contours
            .iter()
            .filter(|c| c.border_type == BorderType::Outer)
        {
            points.clear();
            points.extend(
                c.points
                    .iter()
                    .map(|p| [f64::from(p.x) + 0.5, f64::from(p.y) + 0.5]),
            );
            let Some(rect) = min_area_rect(points) else {
                continue;
            };
            examine_contour(cfg, mask, c, rect, (w, h), marker_px, candidates, out);
        }
        measure_candidates(img, cfg, level, candidates, sides, out);
        out.detections
            .sort_by(|a, b| a.rect.center_px[0].total_cmp(&b.rect.center_px[0]));
    }

    /// Steps 2 and 3 on windows around the mask's blobs, into `self.contours`, in image
    /// coordinates. Windows are the blobs' boxes grown by [`ROI_MARGIN_PX`]; blobs whose windows
    /// overlap share one, so no edge curve crosses a window's side and each window's Canny sees
    /// exactly what the whole frame's would.
    fn windowed_contours(&mut self, cfg: &IdentifyConfig) {
        let (w, h) = self.mask.dimensions();
        let wins = &mut self.windows;
        self.runs.blob_boxes(self.mask.as_raw(), w as usize, wins);
        if wins.len() > MAX_WINDOWS {
            // A cluttered frame: merging windows would cost more than Canny on the whole frame.
            self.contours_in([0, 0, w, h], cfg);
            return;
        }
        let m = i64::from(ROI_MARGIN_PX);
        for b in wins.iter_mut() {
            *b = [b[0] - m, b[1] - m, b[2] + m, b[3] + m];
        }
        merge_overlapping(wins);
        wins.sort_unstable();
        for k in 0..self.windows.len() {
            let win = self.windows[k];
            let x0 = win[0].clamp(0, i64::from(w)) as u32;
            let y0 = win[1].clamp(0, i64::from(h)) as u32;
            let x1 = (win[2] + 1).clamp(0, i64::from(w)) as u32;
            let y1 = (win[3] + 1).clamp(0, i64::from(h)) as u32;
            if x1 <= x0 || y1 <= y0 {
                continue;
            }
            self.contours_in([x0, y0, x1 - x0, y1 - y0], cfg);
        }
    }

    /// Steps 2 and 3 on the window `[x0, y0, width, height]` of the mask, the contours appended
    /// to `self.contours` in image coordinates (without parents: windows are traced apart).
    fn contours_in(&mut self, [x0, y0, ww, wh]: [u32; 4], cfg: &IdentifyConfig) {
        // `validate` keeps `canny_low` above zero, where this Canny is imageproc's.
        let win = [x0 as usize, y0 as usize, ww as usize, wh as usize];
        self.canny.run(
            &self.mask,
            win,
            cfg.canny_low,
            cfg.canny_high,
            &mut self.edges,
        );
        let found = imageproc::contours::find_contours::<i32>(&self.edges);
        let (w, h) = self.mask.dimensions();
        let whole = (x0, y0, ww, wh) == (0, 0, w, h);
        for mut c in found {
            for p in &mut c.points {
                p.x += x0 as i32;
                p.y += y0 as i32;
            }
            if !whole {
                c.parent = None;
            }
            self.contours.push(c);
        }
    }
}

/// The binary mask of step 1 (255 above `level`, else 0) into `mask`, reusing its buffer.
fn threshold_into(mask: &mut GrayImage, img: &GrayImage, level: u8) {
    let (w, h) = img.dimensions();
    let mut buf = std::mem::take(mask).into_raw();
    buf.clear();
    // An image's buffer may be longer than its pixels; the mask holds the pixels only.
    let n = w as usize * h as usize;
    buf.extend(
        img.as_raw()[..n]
            .iter()
            .map(|&p| if p > level { 255 } else { 0 }),
    );
    *mask = GrayImage::from_raw(w, h, buf).unwrap_or_else(|| GrayImage::new(w, h));
}

/// Merges overlapping windows `[x0, y0, x1, y1]` (inclusive) until none overlap.
fn merge_overlapping(wins: &mut Vec<[i64; 4]>) {
    let overlap =
        |a: &[i64; 4], b: &[i64; 4]| a[0] <= b[2] && b[0] <= a[2] && a[1] <= b[3] && b[1] <= a[3];
    loop {
        let mut merged = false;
        let mut i = 0;
        while i < wins.len() {
            let mut j = i + 1;
            while j < wins.len() {
                if overlap(&wins[i], &wins[j]) {
                    let b = wins.swap_remove(j);
                    let a = &mut wins[i];
                    *a = [
                        a[0].min(b[0]),
                        a[1].min(b[1]),
                        a[2].max(b[2]),
                        a[3].max(b[3]),
                    ];
                    merged = true;
                } else {
                    j += 1;
                }
            }
            i += 1;
        }
        if !merged {
            break;
        }
    }
}

/// The border and marker checks and steps 4 and 5 for one outer contour with rectangle `rect`:
/// a rejection, or candidates (the contour's own, or its split parts).
#[allow(clippy::too_many_arguments)]
fn examine_contour(
    cfg: &IdentifyConfig,
    mask: &GrayImage,
    c: &imageproc::contours::Contour<i32>,
    rect: ImageRect,
    size: (u32, u32),
    marker_px: Option<[f64; 2]>,
    candidates: &mut Vec<Candidate>,
    out: &mut Identification,
) {
    // A box cut by the border has an open edge curve: say so rather than "not rectangular"
    // (for curves long enough to be a box's).
    if let Some(reason) = obstructed(&rect, cfg, size, marker_px, Some(cfg.min_length_px)) {
        out.rejections.push(Rejection {
            center_px: rect.center_px,
            reason,
        });
        return;
    }
    // Step 4 and 5.
    let area = imageproc::geometry::contour_area(&c.points);
    match paper_filters(cfg, c.points.len(), &rect, area) {
        Err(reason) => {
            // Two boxes closer than a pixel or two (a bent hinged pair) make one edge curve
            // that is no rectangle; split it where the threshold separates them
            // (4-connected: the gap between them is a 1-pixel diagonal line).
            let split = matches!(reason, RejectReason::NotRectangular { .. })
                && split_merged(
                    cfg,
                    mask,
                    &rect,
                    Look::Second,
                    candidates,
                    &mut out.rejections,
                );
            if !split {
                out.rejections.push(Rejection {
                    center_px: rect.center_px,
                    reason,
                });
            }
        }
        Ok(ratio) => {
            // Edge linking can join neighbours: count the threshold blobs under the rectangle.
            if !split_merged(
                cfg,
                mask,
                &rect,
                Look::First,
                candidates,
                &mut out.rejections,
            ) {
                candidates.push((rect, c.points.len(), ratio, false));
            }
        }
    }
}

/// Why `rect` cannot be measured where it is: cut by the image border (when at least
/// `border_min_length_px` long, if given) or under the marker, the pusher, with the arm in the
/// way.
fn obstructed(
    rect: &ImageRect,
    cfg: &IdentifyConfig,
    (w, h): (u32, u32),
    marker_px: Option<[f64; 2]>,
    border_min_length_px: Option<f64>,
) -> Option<RejectReason> {
    if touches_border(rect, cfg.border_margin_px, w, h)
        && border_min_length_px.is_none_or(|l| rect.length_px >= l)
    {
        return Some(RejectReason::TouchesBorder);
    }
    if let Some(m) = marker_px
        && rect.contains(m, cfg.arm_margin_px)
    {
        return Some(RejectReason::ArmInView);
    }
    None
}

/// The detections of the candidates that pass (the split ones were not checked for the border
/// and the marker yet), refined to sub-pixel sides when `cfg.refine`.
fn measure_candidates(
    img: &GrayImage,
    cfg: &IdentifyConfig,
    level: u8,
    candidates: &mut Vec<Candidate>,
    scratch: &mut SideScratch,
    out: &mut Identification,
) {
    let (w, h) = img.dimensions();
    for (rect, contour_points, area_ratio, split) in candidates.drain(..) {
        if let Some(reason) = obstructed(&rect, cfg, (w, h), out.marker_px, None) {
            out.rejections.push(Rejection {
                center_px: rect.center_px,
                reason,
            });
            continue;
        }
        let (refined, sides) = if cfg.refine {
            refine(img, &rect, f64::from(level), cfg, scratch)
        } else {
            (rect, Default::default())
        };
        out.detections.push(Detection {
            rect: refined,
            coarse: rect,
            contour_points,
            area_ratio,
            split,
            sides,
        });
    }
}

/// Most pixels [`split_merged`] erodes to part two boxes that touch. A corner pressed into a
/// neighbour's side (a hinged pair bent past its modelled limit: the regression test
/// `perception/tests/sim_accuracy.rs` renders one) needs 3 at the default camera's 2.2 mm per
/// pixel; 2 loses both boxes. The first erosion that parts the
/// blob is taken, so a larger bound costs nothing where a smaller one does.
const MAX_SPLIT_EROSION_PX: u8 = 4;

/// A candidate's parts: (rectangle, boundary points, area ratio, split).
type Candidate = (ImageRect, usize, f64, bool);

/// Which look [`split_merged`] takes at a contour's threshold blobs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Look {
    /// A contour that passed steps 4 and 5: did edge linking join neighbours? 8-connected
    /// blobs, each judged by its boundary's area.
    First,
    /// A contour that is no rectangle: two boxes closer than a pixel or two. 4-connected blobs
    /// (the gap is a 1-pixel diagonal line), eroded if need be, a single blob examined too, each
    /// judged by its pixel count.
    Second,
}

/// When the threshold blobs under `rect` are two or more, records the merge, examines each blob
/// on its own (those passing steps 4 and 5 become candidates) and returns true; false for a
/// single blob. On [`Look::Second`] the mask is also eroded by up to [`MAX_SPLIT_EROSION_PX`] to
/// part touching boxes, and a single blob is examined too.
fn split_merged(
    cfg: &IdentifyConfig,
    mask: &GrayImage,
    rect: &ImageRect,
    look: Look,
    candidates: &mut Vec<Candidate>,
    rejections: &mut Vec<Rejection>,
) -> bool {
    let second_look = look == Look::Second;
    let connectivity = if second_look {
        Connectivity::Four
    } else {
        Connectivity::Eight
    };
    let mut labels = LocalLabels::new(mask, rect, connectivity);
    let mut blobs = blobs_in(&labels, rect);
    // Boxes touching at a corner (a hinged pair bent to its limit) share a few pixels: an
    // erosion by the 4-neighbour cross (one pixel, then more) parts them; each part's rectangle
    // is then grown back by the pixels the erosion took (refinement measures the sides from the
    // image anyway).
    let mut grow_px = 0.0;
    if second_look && blobs.len() < 2 {
        for k in 1..=MAX_SPLIT_EROSION_PX {
            let eroded =
                imageproc::morphology::erode(mask, imageproc::distance_transform::Norm::L1, k);
            let l = LocalLabels::new(&eroded, rect, connectivity);
            let b = blobs_in(&l, rect);
            if b.len() >= 2 {
                (labels, blobs, grow_px) = (l, b, f64::from(k));
                break;
            }
        }
    }
    if blobs.len() >= 2 {
        rejections.push(Rejection {
            center_px: rect.center_px,
            reason: RejectReason::Merged { blobs: blobs.len() },
        });
    } else if !(second_look && blobs.len() == 1) {
        return false;
    }
    // One blob on a second look: the edge curve ran into a neighbour's through a gap of a pixel
    // or two (the threshold keeps them apart); the blob is examined on its own.
    for label in blobs {
        let boundary = blob_boundary(&labels, label, rect);
        let Some(mut r) = min_area_rect(&boundary) else {
            continue;
        };
        let a = if second_look {
            // Its pixels against its rectangle (of pixel centres, one pixel short each way):
            // the hull of a ragged blob (noise) fills its rectangle as well as a box does.
            let (w, h) = labels.size;
            let pixels = rect_pixels(&r, w, h)
                .filter(|&(x, y)| labels.get(i64::from(x), i64::from(y)) == label)
                .count() as f64;
            pixels * r.length_px * r.breadth_px / ((r.length_px + 1.0) * (r.breadth_px + 1.0))
        } else {
            let pts: Vec<Point<i32>> = boundary_chain(&boundary);
            imageproc::geometry::contour_area(&pts)
        };
        let filtered = paper_filters(cfg, boundary.len(), &r, a);
        r.length_px += 2.0 * grow_px;
        r.breadth_px += 2.0 * grow_px;
        match filtered {
            Ok(ratio) => candidates.push((r, boundary.len(), ratio, true)),
            Err(reason) => rejections.push(Rejection {
                center_px: r.center_px,
                reason,
            }),
        }
    }
    true
}

fn touches_border(rect: &ImageRect, margin: f64, w: u32, h: u32) -> bool {
    rect.corners().iter().any(|p| {
        p[0] < margin
            || p[1] < margin
            || p[0] > f64::from(w) - margin
            || p[1] > f64::from(h) - margin
    })
}

/// More blobs than this and [`windowed_contours`] runs on the whole frame.
const MAX_WINDOWS: usize = 64;

/// Steps 4 and 5; the area ratio when the candidate passes.
fn paper_filters(
    cfg: &IdentifyConfig,
    points: usize,
    rect: &ImageRect,
    contour_area: f64,
) -> Result<f64, RejectReason> {
    if points <= cfg.min_points {
        return Err(RejectReason::TooFewPoints { points });
    }
    if rect.length_px < cfg.min_length_px || rect.breadth_px < cfg.min_breadth_px {
        return Err(RejectReason::TooSmall {
            length_px: rect.length_px,
            breadth_px: rect.breadth_px,
        });
    }
    let area_ratio = contour_area / (rect.length_px * rect.breadth_px).max(1e-9);
    if area_ratio <= cfg.min_area_ratio {
        return Err(RejectReason::NotRectangular { area_ratio });
    }
    Ok(area_ratio)
}

fn rect_pixels(rect: &ImageRect, w: u32, h: u32) -> impl Iterator<Item = (u32, u32)> + '_ {
    let c = rect.corners();
    let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for p in c {
        x0 = x0.min(p[0]);
        y0 = y0.min(p[1]);
        x1 = x1.max(p[0]);
        y1 = y1.max(p[1]);
    }
    let cx = |v: f64| v.clamp(0.0, f64::from(w)) as u32;
    let cy = |v: f64| v.clamp(0.0, f64::from(h)) as u32;
    let (x0, x1, y0, y1) = (cx(x0.floor()), cx(x1.ceil()), cy(y0.floor()), cy(y1.ceil()));
    (y0..y1)
        .flat_map(move |y| (x0..x1).map(move |x| (x, y)))
        .filter(move |&(x, y)| rect.contains([f64::from(x) + 0.5, f64::from(y) + 0.5], 1.0))
}

/// Connected components of the threshold mask over a rectangle's bounding box (grown by 2 px):
/// labelling only there costs a fraction of labelling the frame.
struct LocalLabels {
    x0: u32,
    y0: u32,
    /// Image size, for [`rect_pixels`].
    size: (u32, u32),
    /// Width and height of the labelled box.
    label_size: (u32, u32),
    /// Labels over the box, row by row, numbered as imageproc's `connected_components` does.
    labels: Vec<u32>,
}

impl LocalLabels {
    fn new(mask: &GrayImage, rect: &ImageRect, connectivity: Connectivity) -> Self {
        let (w, h) = mask.dimensions();
        let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for p in rect.corners() {
            x0 = x0.min(p[0]);
            y0 = y0.min(p[1]);
            x1 = x1.max(p[0]);
            y1 = y1.max(p[1]);
        }
        let cx = |v: f64| v.clamp(0.0, f64::from(w)) as u32;
        let cy = |v: f64| v.clamp(0.0, f64::from(h)) as u32;
        let (x0, x1) = (cx(x0.floor() - 2.0), cx(x1.ceil() + 2.0));
        let (y0, y1) = (cy(y0.floor() - 2.0), cy(y1.ceil() + 2.0));
        let mut labels = Vec::new();
        let win = [x0, y0, x1 - x0, y1 - y0].map(|v| v as usize);
        RunLabeller::default().label_window(
            mask.as_raw(),
            w as usize,
            win,
            connectivity == Connectivity::Eight,
            &mut labels,
        );
        Self {
            x0,
            y0,
            size: (w, h),
            label_size: (x1 - x0, y1 - y0),
            labels,
        }
    }

    /// The label at image pixel `(x, y)`; 0 outside the box or on the background.
    fn get(&self, x: i64, y: i64) -> u32 {
        let (lx, ly) = (x - i64::from(self.x0), y - i64::from(self.y0));
        let (w, h) = self.label_size;
        if lx < 0 || ly < 0 || lx >= i64::from(w) || ly >= i64::from(h) {
            return 0;
        }
        self.labels[ly as usize * w as usize + lx as usize]
    }
}

/// Labels of threshold blobs that fill a significant part of the rectangle.
fn blobs_in(labels: &LocalLabels, rect: &ImageRect) -> Vec<u32> {
    let (w, h) = labels.size;
    let mut count: Vec<(u32, usize)> = Vec::new();
    for (x, y) in rect_pixels(rect, w, h) {
        let l = labels.get(i64::from(x), i64::from(y));
        if l == 0 {
            continue;
        }
        match count.iter_mut().find(|(k, _)| *k == l) {
            Some(e) => e.1 += 1,
            None => count.push((l, 1)),
        }
    }
    let area = rect.length_px * rect.breadth_px;
    let min = (0.05 * area).max(20.0) as usize;
    let mut out: Vec<u32> = count
        .into_iter()
        .filter(|(_, n)| *n >= min)
        .map(|(l, _)| l)
        .collect();
    out.sort_unstable();
    out
}

/// Boundary pixels (centres) of blob `label` inside `rect`: pixels of the blob with a
/// 4-neighbour outside it.
fn blob_boundary(labels: &LocalLabels, label: u32, rect: &ImageRect) -> Vec<[f64; 2]> {
    let (w, h) = labels.size;
    let is = |x: i64, y: i64| labels.get(x, y) == label;
    rect_pixels(rect, w, h)
        .filter(|&(x, y)| {
            let (x, y) = (i64::from(x), i64::from(y));
            is(x, y) && !(is(x - 1, y) && is(x + 1, y) && is(x, y - 1) && is(x, y + 1))
        })
        .map(|(x, y)| [f64::from(x) + 0.5, f64::from(y) + 0.5])
        .collect()
}

/// The boundary's convex hull as an integer polygon, for its area (a blob of a convex box is its
/// hull up to pixel steps).
fn boundary_chain(boundary: &[[f64; 2]]) -> Vec<Point<i32>> {
    convex_hull(boundary)
        .into_iter()
        .map(|p| Point::new(p[0].floor() as i32, p[1].floor() as i32))
        .collect()
}

/// Bilinear grey level at a continuous image point (clamped to the image).
fn sample(img: &GrayImage, p: [f64; 2]) -> f64 {
    let (w, h) = img.dimensions();
    let x = (p[0] - 0.5).clamp(0.0, f64::from(w - 1));
    let y = (p[1] - 0.5).clamp(0.0, f64::from(h - 1));
    // Truncation is the floor here: both are clamped to be non-negative.
    let (x0, y0) = (x as u32, y as u32);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = (x - f64::from(x0), y - f64::from(y0));
    // Indexing the buffer directly: the coordinates are clamped inside it.
    let raw = img.as_raw();
    let (r0, r1) = (y0 as usize * w as usize, y1 as usize * w as usize);
    let g = |r: usize, x: u32| f64::from(raw[r + x as usize]);
    (g(r0, x0) * (1.0 - fx) + g(r0, x1) * fx) * (1.0 - fy)
        + (g(r1, x0) * (1.0 - fx) + g(r1, x1) * fx) * fy
}

/// One profile line: the samples at `base + dn[i]`, where `dn[i]` is the offset `d n` of the
/// `i`-th sample along the side's normal, taken as they are asked for. Where the whole line keeps
/// a pixel's distance from the image's right and bottom edges, no clamp in [`sample`] acts, and
/// the samples are taken without them (the same arithmetic, so the same values).
struct Line<'a> {
    img: &'a GrayImage,
    base: [f64; 2],
    dn: &'a [[f64; 2]],
    /// `prof[..filled]` holds the samples taken.
    prof: &'a mut [f64],
    filled: usize,
    inside: bool,
}

/// [`sample`] at `base + q` of an image `wu` pixels wide, for a point whose clamps do not act
/// (a pixel's distance inside the right and bottom edges, not left of or above the first
/// pixel's centre).
#[inline]
fn bilinear_inside(raw: &[u8], wu: usize, base: [f64; 2], q: [f64; 2]) -> f64 {
    let (x, y) = ((base[0] + q[0]) - 0.5, (base[1] + q[1]) - 0.5);
    // Both are positive and within the image: the signed conversion is the floor.
    let (x0, y0) = (x as i64 as usize, y as i64 as usize);
    let (fx, fy) = (x - x0 as f64, y - y0 as f64);
    let k = y0 * wu + x0;
    let g = |k: usize| f64::from(raw[k]);
    (g(k) * (1.0 - fx) + g(k + 1) * fx) * (1.0 - fy)
        + (g(k + wu) * (1.0 - fx) + g(k + wu + 1) * fx) * fy
}

/// Samples taken at once when a crossing's search runs past the ones taken.
const LINE_CHUNK: usize = 8;

impl<'a> Line<'a> {
    fn new(img: &'a GrayImage, base: [f64; 2], dn: &'a [[f64; 2]], prof: &'a mut [f64]) -> Self {
        let (w, h) = img.dimensions();
        let within = |q: &[f64; 2]| {
            const EPS: f64 = 1e-6;
            let (x, y) = ((base[0] + q[0]) - 0.5, (base[1] + q[1]) - 0.5);
            x >= EPS && y >= EPS && x <= f64::from(w) - 2.0 - EPS && y <= f64::from(h) - 2.0 - EPS
        };
        let inside =
            w >= 2 && h >= 2 && dn.first().is_some_and(within) && dn.last().is_some_and(within);
        let n = dn.len().min(prof.len());
        Self {
            img,
            base,
            dn: &dn[..n],
            prof: &mut prof[..n],
            filled: 0,
            inside,
        }
    }

    fn len(&self) -> usize {
        self.dn.len()
    }

    /// The `i`-th sample, computed (`i < len`).
    fn sample_at(&self, i: usize) -> f64 {
        let (base, q) = (self.base, self.dn[i]);
        if self.inside {
            bilinear_inside(self.img.as_raw(), self.img.width() as usize, base, q)
        } else {
            sample(self.img, [base[0] + q[0], base[1] + q[1]])
        }
    }

    /// The `i`-th sample (`i < len`), from those taken if it is.
    #[cfg(test)]
    fn get(&self, i: usize) -> f64 {
        if i < self.filled {
            self.prof[i]
        } else {
            self.sample_at(i)
        }
    }

    /// The samples `from, from + stride, ...` to the line's end into `out` (cleared first), from
    /// those taken where they are; the others are computed and not kept.
    fn strided(&self, from: usize, stride: usize, out: &mut Vec<f64>) {
        out.clear();
        let mut i = from;
        while i < self.filled.min(self.len()) {
            out.push(self.prof[i]);
            i += stride;
        }
        let rest = (i..self.len()).step_by(stride.max(1));
        if self.inside {
            let (raw, wu) = (self.img.as_raw(), self.img.width() as usize);
            out.extend(rest.map(|j| bilinear_inside(raw, wu, self.base, self.dn[j])));
        } else {
            out.extend(rest.map(|j| self.sample_at(j)));
        }
    }

    /// Takes the samples up to index `i` (clamped to the line).
    fn fill_to(&mut self, i: usize) {
        let end = (i + 1).min(self.len());
        if self.filled >= end {
            return;
        }
        let (base, dn) = (self.base, &self.dn[self.filled..end]);
        let out = &mut self.prof[self.filled..end];
        if self.inside {
            let (raw, wu) = (self.img.as_raw(), self.img.width() as usize);
            for (v, &q) in out.iter_mut().zip(dn) {
                *v = bilinear_inside(raw, wu, base, q);
            }
        } else {
            for (v, q) in out.iter_mut().zip(dn) {
                *v = sample(self.img, [base[0] + q[0], base[1] + q[1]]);
            }
        }
        self.filled = end;
    }

    /// The samples `i..=j` (clamped to the line), taken.
    fn span(&mut self, i: usize, j: usize) -> &[f64] {
        self.fill_to(j);
        let j = j.min(self.len().saturating_sub(1));
        &self.prof[i.min(j)..=j]
    }

    /// First downward crossing of `level` from index `from`, linearly interpolated, as a
    /// distance along the normal; the samples are taken as far as the search goes.
    fn crossing(&mut self, level: f64, from: usize) -> Option<f64> {
        for i in from.max(1)..self.len() {
            if i >= self.filled {
                self.fill_to(i + LINE_CHUNK);
            }
            let (a, b) = (self.prof[i - 1], self.prof[i]);
            if a >= level && b < level {
                return Some(
                    PROFILE_START_PX
                        + PROFILE_STEP_PX * ((i - 1) as f64 + (a - level) / (a - b).max(1e-9)),
                );
            }
        }
        None
    }
}

/// The element at index `len / 2` of `v` sorted (NaN for an empty `v`); `v` is reordered.
fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let k = v.len() / 2;
    *v.select_nth_unstable_by(k, f64::total_cmp).1
}

/// [`median`] of a copy of `v` for the few samples of a side face: sorted by insertion on the
/// stack when they fit (the same element), else through `keys`.
fn small_median(v: &[f64], keys: &mut Vec<u64>) -> f64 {
    const N: usize = 8;
    if v.is_empty() || v.len() > N {
        return order_statistic(v, v.len() / 2, keys);
    }
    let mut s = [0.0; N];
    for (i, &x) in v.iter().enumerate() {
        let mut j = i;
        while j > 0 && s[j - 1] > x {
            s[j] = s[j - 1];
            j -= 1;
        }
        s[j] = x;
    }
    s[v.len() / 2]
}

/// The element at index `r` of `v` sorted (NaN when there is none). The values are grey levels,
/// finite and not negative, whose bit patterns sort as the values do.
fn order_statistic(v: &[f64], r: usize, keys: &mut Vec<u64>) -> f64 {
    if r >= v.len() {
        return f64::NAN;
    }
    keys.clear();
    keys.extend(v.iter().map(|x| x.to_bits()));
    f64::from_bits(*keys.select_nth_unstable(r).1)
}

/// The median of the darkest third of `v`: the element at half the third's length in sorted
/// order (NaN for an empty `v`).
fn darkest_third_median(v: &[f64], keys: &mut Vec<u64>) -> f64 {
    let r = v.len().div_ceil(3) / 2;
    // The r + 1 smallest so far, sorted, on the stack when they fit: most values are rejected
    // with one comparison.
    const N: usize = 16;
    if r >= N || r >= v.len() {
        return order_statistic(v, r, keys);
    }
    let mut low = [f64::INFINITY; N];
    let low = &mut low[..=r];
    for &x in v {
        if x < low[r] {
            let mut j = r;
            while j > 0 && low[j - 1] > x {
                low[j] = low[j - 1];
                j -= 1;
            }
            low[j] = x;
        }
    }
    low[r]
}

/// Total-least-squares line through points: (point on it, unit direction).
pub(crate) fn fit_line(pts: &[[f64; 2]]) -> Option<([f64; 2], [f64; 2])> {
    if pts.len() < 2 {
        return None;
    }
    let n = pts.len() as f64;
    let (mx, my) = pts
        .iter()
        .fold((0.0, 0.0), |a, p| (a.0 + p[0] / n, a.1 + p[1] / n));
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for p in pts {
        let (dx, dy) = (p[0] - mx, p[1] - my);
        sxx += dx * dx;
        sxy += dx * dy;
        syy += dy * dy;
    }
    let theta = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    Some(([mx, my], [theta.cos(), theta.sin()]))
}

fn intersect(a: ([f64; 2], [f64; 2]), b: ([f64; 2], [f64; 2])) -> Option<[f64; 2]> {
    let (p, d) = a;
    let (q, e) = b;
    let den = d[0] * e[1] - d[1] * e[0];
    if den.abs() < 1e-6 {
        return None;
    }
    let t = ((q[0] - p[0]) * e[1] - (q[1] - p[1]) * e[0]) / den;
    Some([p[0] + t * d[0], p[1] + t * d[1]])
}

/// Narrowest side face that is measured, pixels.
const MIN_SIDE_WIDTH_PX: f64 = 1.2;

/// Sub-pixel sides: along each side's outward normal, the crossing of the level halfway between
/// the top face and what lies just beyond it; then, if a side face shows, the crossing halfway
/// between the side face and the table.
fn refine(
    img: &GrayImage,
    rect: &ImageRect,
    threshold: f64,
    cfg: &IdentifyConfig,
    scratch: &mut SideScratch,
) -> (ImageRect, [SideEdges; 4]) {
    let sides = measure_sides(img, rect, threshold, cfg, scratch);
    let mut lines = [None; 4];
    for (line, side) in lines.iter_mut().zip(&sides) {
        if side.top_px.len() >= 3 {
            *line = fit_line(&side.top_px);
        }
    }
    let mut corners = [[0.0; 2]; 4];
    for (k, corner) in corners.iter_mut().enumerate() {
        // Corner k lies between sides (k, k+1) in the order +e1, +e2, -e1, -e2.
        match (lines[k], lines[(k + 1) % 4]) {
            (Some(l0), Some(l1)) => match intersect(l0, l1) {
                Some(p) => *corner = p,
                None => return (*rect, sides),
            },
            _ => return (*rect, sides),
        }
    }
    // corners: (+e1,+e2), (+e2,-e1), (-e1,-e2), (-e2,+e1)
    let center = [
        corners.iter().map(|p| p[0]).sum::<f64>() / 4.0,
        corners.iter().map(|p| p[1]).sum::<f64>() / 4.0,
    ];
    let dist = |p: [f64; 2], q: [f64; 2]| (p[0] - q[0]).hypot(p[1] - q[1]);
    // Sides along e1: corner 1 -> corner 0 and corner 2 -> corner 3.
    let l = (dist(corners[0], corners[1]) + dist(corners[3], corners[2])) / 2.0;
    let br = (dist(corners[0], corners[3]) + dist(corners[1], corners[2])) / 2.0;
    let v = [
        corners[0][0] - corners[1][0] + corners[3][0] - corners[2][0],
        corners[0][1] - corners[1][1] + corners[3][1] - corners[2][1],
    ];
    let refined = ImageRect::from_frame(center, v, l, br);
    if !(refined.length_px.is_finite()
        && (refined.center_px[0] - rect.center_px[0])
            .hypot(refined.center_px[1] - rect.center_px[1])
            < 3.0
        && (refined.length_px - rect.length_px).abs() < 4.0
        && (refined.breadth_px - rect.breadth_px).abs() < 4.0)
    {
        return (*rect, sides);
    }
    (refined, sides)
}

/// Distance between neighbouring profile lines along a side, pixels.
const LINE_SPACING_PX: f64 = 1.5;

/// The number of profile lines [`measure_sides`] takes along a side of half-length `half_t`.
pub(crate) fn lines_along(half_t: f64) -> usize {
    ((2.0 * half_t / LINE_SPACING_PX) as usize).clamp(5, 200)
}

/// The table's level beyond a side is taken from one profile sample in this many, 2 px apart:
/// each bilinear sample reads a 2 x 2 patch, so the samples together still read about every
/// pixel along the profile (neighbouring samples a quarter pixel apart share their pixels).
const TABLE_STRIDE: usize = 8;

/// Profile step along a side's normal, pixels.
const PROFILE_STEP_PX: f64 = 0.25;

/// Where a profile starts, along the normal from the side, pixels.
const PROFILE_START_PX: f64 = -3.0;

/// The buffers of [`measure_sides`], kept between boxes.
#[derive(Debug, Clone, Default)]
pub(crate) struct SideScratch {
    /// The centre's samples.
    inner: Vec<f64>,
    /// One profile line.
    prof: Vec<f64>,
    /// The offsets `d n` of a profile's samples along the side's normal.
    dn: Vec<[f64; 2]>,
    /// Selection keys.
    keys: Vec<u64>,
    /// The samples the table's level is taken from.
    table: Vec<f64>,
    /// The top edge's points as if the table lay beyond the side.
    bare_top: Vec<[f64; 2]>,
    /// And as if a side face did.
    side_top: Vec<[f64; 2]>,
}

/// The edge points of `rect`'s four sides (order `+e1, +e2, -e1, -e2` of its axes), measured
/// along each side's outward normal as [`refine`] describes, from 3 px inside the side to
/// [`IdentifyConfig::side_search_px`] beyond it.
pub(crate) fn measure_sides(
    img: &GrayImage,
    rect: &ImageRect,
    threshold: f64,
    cfg: &IdentifyConfig,
    scratch: &mut SideScratch,
) -> [SideEdges; 4] {
    let SideScratch {
        inner,
        prof,
        dn,
        keys,
        table,
        bare_top,
        side_top,
    } = scratch;
    let (e1, e2) = rect.axes();
    let c = rect.center_px;
    let (a, b) = (rect.length_px / 2.0, rect.breadth_px / 2.0);
    inner.clear();
    for i in -4..=4 {
        for j in -4..=4 {
            let (s, t) = (f64::from(i) / 8.0 * a, f64::from(j) / 8.0 * b);
            inner.push(sample(
                img,
                [c[0] + s * e1[0] + t * e2[0], c[1] + s * e1[1] + t * e2[1]],
            ));
        }
    }
    let i_in = median(inner);
    let mut sides: [SideEdges; 4] = Default::default();
    let (step, d0) = (PROFILE_STEP_PX, PROFILE_START_PX);
    let nsamp = ((cfg.side_search_px - d0) / step) as usize + 1;
    prof.clear();
    prof.resize(nsamp, 0.0);
    let idx = |d: f64| (((d - d0) / step).max(0.0) as usize).min(nsamp - 1);
    for (k, side) in sides.iter_mut().enumerate() {
        let sgn = if k < 2 { 1.0 } else { -1.0 };
        let (n, t, half_n, half_t) = if k.is_multiple_of(2) {
            ([sgn * e1[0], sgn * e1[1]], e2, a, b)
        } else {
            ([sgn * e2[0], sgn * e2[1]], e1, b, a)
        };
        side.normal = n;
        dn.clear();
        dn.extend((0..nsamp).map(|i| {
            let d = d0 + step * i as f64;
            [d * n[0], d * n[1]]
        }));
        bare_top.clear();
        side_top.clear();
        let m = lines_along(half_t);
        for j in 0..m {
            let o = (-0.7 + 1.4 * j as f64 / (m - 1) as f64) * half_t;
            let base = [
                c[0] + half_n * n[0] + o * t[0],
                c[1] + half_n * n[1] + o * t[1],
            ];
            let mut line = Line::new(img, base, dn, prof);
            let Some(d1) = line.crossing(threshold.min(i_in - 1.0), 0) else {
                continue;
            };
            let i_adj = small_median(line.span(idx(d1 + 1.0), idx(d1 + 1.75)), keys);
            // The table: the darkest third beyond the edge (a neighbour may lie farther out).
            line.strided(idx(d1 + 1.25), TABLE_STRIDE, table);
            let i_far = darkest_third_median(table, keys);
            let at = |d: f64| [base[0] + d * n[0], base[1] + d * n[1]];
            // The top edge as if the table lay beyond it.
            let bare = line.crossing((i_in + i_far) / 2.0, idx(d1 - 2.0));
            // And as if a side face did, with that face's outer edge.
            let with_side = (i_adj - i_far > cfg.side_min_contrast)
                .then(|| {
                    let d = line.crossing((i_in + i_adj) / 2.0, idx(d1 - 2.0))?;
                    // A side face narrower than this cannot be told from the edge's own blur.
                    let db = line
                        .crossing((i_adj + i_far) / 2.0, idx(d + 0.5))
                        .filter(|db| db - d >= MIN_SIDE_WIDTH_PX)?;
                    Some((d, db))
                })
                .flatten();
            if let Some(d) = bare {
                bare_top.push(at(d));
            }
            if let Some((d, db)) = with_side {
                side_top.push(at(d));
                side.bottom_px.push(at(db));
            }
        }
        // A side face needs most of the side to show it.
        if side.bottom_px.len() * 2 >= bare_top.len().max(1) && side.bottom_px.len() >= 3 {
            side.top_px.extend_from_slice(side_top);
        } else {
            side.bottom_px.clear();
            side.top_px.extend_from_slice(bare_top);
        }
    }
    sides
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The darkest third's median is the element at half the third's length after a sort, for
    /// short and long profiles, with ties and without.
    #[test]
    fn the_darkest_thirds_median_is_the_sorted_element() {
        let mut rng = slp_hal::math::SplitMix64::new(7);
        let mut keys = Vec::new();
        for len in 0..140usize {
            for levels in [3, 40, 256] {
                let v: Vec<f64> = (0..len)
                    .map(|_| (rng.next_u64() % levels) as f64 + 0.25 * (rng.next_u64() % 2) as f64)
                    .collect();
                let mut sorted = v.clone();
                sorted.sort_by(f64::total_cmp);
                let want = sorted.get(len.div_ceil(3) / 2).copied().unwrap_or(f64::NAN);
                let got = darkest_third_median(&v, &mut keys);
                assert_eq!(got.to_bits(), want.to_bits(), "{v:?}");
            }
        }
    }

    /// A line's samples, taken as its crossings ask for them, are those of the whole profile,
    /// and its crossings are the first ones of the whole profile, inside the image and across
    /// its border (where the samples are clamped).
    #[test]
    fn a_lines_crossings_are_those_of_its_whole_profile() {
        let (w, h) = (90u32, 70u32);
        let img = GrayImage::from_fn(w, h, |x, y| {
            let v = (x * 37 + y * 91 + (x * y) % 23) % 256;
            image::Luma([if (25..60).contains(&x) && (20..50).contains(&y) {
                200
            } else {
                v as u8 / 3
            }])
        });
        let n = 113;
        let mut prof = vec![0.0; n];
        let mut checked = 0;
        for (k, base) in [
            [60.2, 35.7],
            [40.0, 49.9],
            [2.5, 3.1],
            [88.7, 60.3],
            [30.3, 1.2],
        ]
        .into_iter()
        .enumerate()
        {
            let a = 0.4 + 1.3 * k as f64;
            let nrm = [a.cos(), a.sin()];
            let dn: Vec<[f64; 2]> = (0..n)
                .map(|i| {
                    let d = PROFILE_START_PX + PROFILE_STEP_PX * i as f64;
                    [d * nrm[0], d * nrm[1]]
                })
                .collect();
            let whole: Vec<f64> = dn
                .iter()
                .map(|q| sample(&img, [base[0] + q[0], base[1] + q[1]]))
                .collect();
            for level in [20.0, 60.0, 120.0, 190.0] {
                for from in [0, 5, 40, 112, 200] {
                    let want = (from.max(1)..n).find_map(|i| {
                        let (a, b) = (whole[i - 1], whole[i]);
                        (a >= level && b < level).then(|| {
                            PROFILE_START_PX
                                + PROFILE_STEP_PX
                                    * ((i - 1) as f64 + (a - level) / (a - b).max(1e-9))
                        })
                    });
                    let mut line = Line::new(&img, base, &dn, &mut prof);
                    let got = line.crossing(level, from);
                    assert_eq!(
                        got.map(f64::to_bits),
                        want.map(f64::to_bits),
                        "{base:?} {level} {from}"
                    );
                    checked += usize::from(want.is_some());
                    for i in [0, 17, 64, 112] {
                        assert_eq!(line.get(i).to_bits(), whole[i].to_bits());
                    }
                    let mut strided = Vec::new();
                    line.strided(from.min(n), 8, &mut strided);
                    let want: Vec<f64> = whole.iter().skip(from).step_by(8).copied().collect();
                    assert_eq!(strided, want);
                    assert_eq!(line.span(3, 9), &whole[3..=9]);
                }
            }
        }
        assert!(checked > 20, "{checked}");
    }

    /// `GrayImage::from_raw` accepts a buffer longer than the pixels; what lies beyond them is
    /// not part of the image.
    #[test]
    fn bytes_beyond_an_images_pixels_are_ignored() {
        let (w, h) = (64u32, 48u32);
        let img = GrayImage::from_fn(w, h, |x, y| {
            let inside = (20..44).contains(&x) && (14..34).contains(&y);
            image::Luma([if inside { 215 } else { 70 }])
        });
        let mut raw = img.as_raw().clone();
        raw.extend(std::iter::repeat_n(255u8, 3 * w as usize));
        let Some(long) = GrayImage::from_raw(w, h, raw) else {
            panic!("image refused a longer buffer");
        };
        for polarity in [Polarity::BrightOnDark, Polarity::DarkOnBright] {
            let cfg = IdentifyConfig {
                polarity,
                ..IdentifyConfig::default()
            };
            let (a, b) = if polarity == Polarity::BrightOnDark {
                (img.clone(), long.clone())
            } else {
                let mut a = img.clone();
                image::imageops::invert(&mut a);
                let mut raw = a.as_raw().clone();
                raw.extend(std::iter::repeat_n(0u8, 3 * w as usize));
                let Some(b) = GrayImage::from_raw(w, h, raw) else {
                    panic!("image refused a longer buffer");
                };
                (a, b)
            };
            let want = identify_image(&a, &cfg);
            assert!(
                want.as_ref().is_ok_and(|id| id.detections.len() == 1),
                "{want:?}"
            );
            assert_eq!(identify_image(&b, &cfg), want, "{polarity:?}");
        }
    }
}
