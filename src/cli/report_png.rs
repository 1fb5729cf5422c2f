//! The pictures of `slp run --report DIR`: the top view of the boxes' paths
//! ([`write_paths_png`]), the learning curves ([`write_learning_png`]) and the camera frame with
//! the goal and observed footprints ([`write_camera_png`], like the paper's Fig. 8).
//!
//! The inputs are small structs of their own, filled from the executor's report, so the
//! pictures depend on nothing but what they show. Inputs are checked: an empty input or a
//! NaN/infinite number is a [`ReportError`] naming what was wrong, never a panic or a blank
//! picture.
//!
//! # Frames
//! Poses are planar, world frame (= robot base frame), metres and radians; the arm's base axis
//! is the world z axis through the origin.

use std::path::{Path, PathBuf};

use image::{GrayImage, RgbImage};
use slp_hal::PlanarPose;
use slp_planner::PushRecord;

use crate::cli::plot::{
    Axes, Canvas, INK, LegendEntry, PxRect, Stroke, WHITE, box_colour, legend, lighten, text_width,
};

/// Why a picture could not be made.
#[non_exhaustive]
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// The input holds nothing to draw.
    #[error("{picture}: nothing to draw: {what}")]
    Empty {
        /// Which picture.
        picture: &'static str,
        /// What was missing.
        what: &'static str,
    },
    /// A number is NaN or infinite.
    #[error("{picture}: {what} is not finite")]
    NotFinite {
        /// Which picture.
        picture: &'static str,
        /// Which value, e.g. `box 1 observed pose 3`.
        what: String,
    },
    /// The table rectangle is empty or inverted.
    #[error(
        "paths: table rectangle [x_min, x_max, y_min, y_max] = {table_m:?} is empty (needs x_min < x_max, y_min < y_max)"
    )]
    BadTable {
        /// The rectangle given.
        table_m: [f64; 4],
    },
    /// The PNG could not be written.
    #[error("cannot write {}: {source}", path.display())]
    Write {
        /// The path.
        path: PathBuf,
        /// What the encoder or the OS said.
        #[source]
        source: image::ImageError,
    },
}

fn save(img: &RgbImage, path: &Path) -> Result<(), ReportError> {
    img.save_with_format(path, image::ImageFormat::Png)
        .map_err(|source| ReportError::Write {
            path: path.to_owned(),
            source,
        })
}

fn check_pose(
    picture: &'static str,
    what: impl Fn() -> String,
    p: &PlanarPose,
) -> Result<(), ReportError> {
    if p.is_finite() {
        Ok(())
    } else {
        Err(ReportError::NotFinite {
            picture,
            what: what(),
        })
    }
}

fn check_values(
    picture: &'static str,
    what: impl Fn() -> String,
    v: &[f64],
) -> Result<(), ReportError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(ReportError::NotFinite {
            picture,
            what: what(),
        })
    }
}

// ---------------------------------------------------------------------------------------------
// Paths
// ---------------------------------------------------------------------------------------------

/// One box of the top view.
#[derive(Debug, Clone, PartialEq)]
pub struct BoxPaths {
    /// Box id (its colour and label).
    pub id: usize,
    /// Footprint: length (body x), breadth (body y), m.
    pub size_m: [f64; 2],
    /// Start pose.
    pub start: PlanarPose,
    /// Goal pose.
    pub goal: PlanarPose,
    /// Observed poses after each push of this box, in order.
    pub observed: Vec<PlanarPose>,
    /// Planned poses of this box: one sequence per plan (the first plan, then each replan), each
    /// from the plan's start through the pose after each of its steps.
    pub planned: Vec<Vec<PlanarPose>>,
}

/// What the top view shows.
#[derive(Debug, Clone, PartialEq)]
pub struct PathsInput {
    /// The table rectangle `[x_min, x_max, y_min, y_max]`, m (as `slp_planner::Table::bounds`).
    pub table_m: [f64; 4],
    /// The boxes.
    pub boxes: Vec<BoxPaths>,
}

/// Size of the top view, pixels.
pub const PATHS_SIZE_PX: [u32; 2] = [1150, 900];

/// The plot area of the top view (the rest holds the ticks, the labels and the legend).
const PATHS_AREA: PxRect = PxRect {
    x0: 120,
    y0: 50,
    x1: 780,
    y1: 810,
};

fn check_paths(input: &PathsInput) -> Result<(), ReportError> {
    const P: &str = "paths";
    let t = input.table_m;
    check_values(P, || "the table rectangle".into(), &t)?;
    if !(t[0] < t[1] && t[2] < t[3]) {
        return Err(ReportError::BadTable { table_m: t });
    }
    if input.boxes.is_empty() {
        return Err(ReportError::Empty {
            picture: P,
            what: "no boxes",
        });
    }
    for b in &input.boxes {
        let id = b.id;
        check_values(P, || format!("box {id} size"), &b.size_m)?;
        check_pose(P, || format!("box {id} start"), &b.start)?;
        check_pose(P, || format!("box {id} goal"), &b.goal)?;
        for (k, p) in b.observed.iter().enumerate() {
            check_pose(P, || format!("box {id} observed pose {k}"), p)?;
        }
        for (j, plan) in b.planned.iter().enumerate() {
            for (k, p) in plan.iter().enumerate() {
                check_pose(P, || format!("box {id} plan {j} pose {k}"), p)?;
            }
        }
    }
    Ok(())
}

/// The mapping from world x, y (m) to pixels of the top view of `input`: equal scales, x to the
/// right, y up; the view holds the table, every pose drawn, and the arm's base when it is
/// within 0.3 m of the table.
///
/// # Errors
/// As [`write_paths_png`].
pub fn paths_axes(input: &PathsInput) -> Result<Axes, ReportError> {
    check_paths(input)?;
    let t = input.table_m;
    let (mut x, mut y) = ([t[0], t[1]], [t[2], t[3]]);
    let mut grow = |p: [f64; 2]| {
        x = [x[0].min(p[0]), x[1].max(p[0])];
        y = [y[0].min(p[1]), y[1].max(p[1])];
    };
    for b in &input.boxes {
        let r = 0.5 * b.size_m[0].hypot(b.size_m[1]);
        let poses = [b.start, b.goal]
            .into_iter()
            .chain(b.observed.iter().copied())
            .chain(b.planned.iter().flatten().copied());
        for p in poses {
            grow([p.x_m - r, p.y_m - r]);
            grow([p.x_m + r, p.y_m + r]);
        }
    }
    let base_gap = {
        let cx = 0.0f64.clamp(t[0], t[1]);
        let cy = 0.0f64.clamp(t[2], t[3]);
        cx.hypot(cy)
    };
    if base_gap < 0.3 {
        grow([-0.03, -0.03]);
        grow([0.03, 0.03]);
    }
    let pad = 0.04 * (x[1] - x[0]).max(y[1] - y[0]);
    Ok(Axes::equal(
        PATHS_AREA,
        [x[0] - pad, x[1] + pad],
        [y[0] - pad, y[1] + pad],
    ))
}

fn footprint_px(ax: &Axes, pose: &PlanarPose, size_m: [f64; 2]) -> [[f64; 2]; 4] {
    let (hl, hb) = (0.5 * size_m[0], 0.5 * size_m[1]);
    [[hl, hb], [-hl, hb], [-hl, -hb], [hl, -hb]].map(|p| ax.to_px(pose.transform_point(p)))
}

/// Draws `n` (its decimal digits) centred on `p`, on a white patch.
fn label(c: &mut Canvas, n: usize, p: [f64; 2], colour: [u8; 3]) {
    let s = n.to_string();
    let w = text_width(&s, 2);
    let (x, y) = (p[0].round() as i64 - w / 2, p[1].round() as i64 - 7);
    c.fill_rect(
        PxRect {
            x0: x - 2,
            y0: y - 2,
            x1: x + w + 1,
            y1: y + 15,
        },
        WHITE,
    );
    c.text(&s, [x, y], 2, colour);
}

/// The top view of `input` as an image of [`PATHS_SIZE_PX`].
///
/// # Errors
/// As [`write_paths_png`], except for writing.
pub fn render_paths(input: &PathsInput) -> Result<RgbImage, ReportError> {
    let ax = paths_axes(input)?;
    let mut c = Canvas::new(PATHS_SIZE_PX[0], PATHS_SIZE_PX[1], WHITE);
    ax.draw(&mut c, 9, 10, "X (M)", "Y (M)");
    c.set_clip(Some(ax.area));
    // The table.
    let t = input.table_m;
    let table = [[t[0], t[2]], [t[1], t[2]], [t[1], t[3]], [t[0], t[3]]].map(|p| ax.to_px(p));
    c.fill_polygon(&table, [200, 170, 110], 0.18);
    c.polygon(&table, &Stroke::solid([150, 120, 70], 2.0));
    // The arm's base.
    let base = ax.to_px([0.0, 0.0]);
    let base_r = 0.08 * ax.px_per_x();
    let ring: Vec<[f64; 2]> = (0..48)
        .map(|k| {
            let a = k as f64 * std::f64::consts::TAU / 48.0;
            [base[0] + base_r * a.cos(), base[1] + base_r * a.sin()]
        })
        .collect();
    c.fill_polygon(&ring, INK, 0.25);
    c.polygon(&ring, &Stroke::solid(INK, 2.0));
    c.cross(base, 8.0, &Stroke::solid(INK, 2.0));
    c.text(
        "ARM BASE",
        [
            base[0].round() as i64 - text_width("ARM BASE", 2) / 2,
            (base[1] + base_r).round() as i64 + 6,
        ],
        2,
        INK,
    );

    for b in &input.boxes {
        let col = box_colour(b.id);
        // Planned paths: the first plan dashed, replans dotted and lighter.
        for (j, plan) in b.planned.iter().enumerate() {
            let pts: Vec<[f64; 2]> = plan.iter().map(|p| ax.to_px([p.x_m, p.y_m])).collect();
            let s = if j == 0 {
                Stroke::dashed(col, 2.0, 10.0, 6.0)
            } else {
                Stroke::dashed(lighten(col, 0.35), 2.0, 2.0, 5.0)
            };
            c.polyline(&pts, &s);
            for p in &pts {
                c.dot(*p, 5.0, s.colour);
            }
        }
    }
    for b in &input.boxes {
        let col = box_colour(b.id);
        c.polygon(
            &footprint_px(&ax, &b.start, b.size_m),
            &Stroke::solid(col, 1.0),
        );
        c.polygon(
            &footprint_px(&ax, &b.goal, b.size_m),
            &Stroke::dashed(col, 3.0, 9.0, 6.0),
        );
        c.cross(
            ax.to_px([b.goal.x_m, b.goal.y_m]),
            5.0,
            &Stroke::solid(col, 1.0),
        );
        // Observed: outlines every few pushes and at the end, the centre path with a dot per
        // push.
        let n = b.observed.len();
        let every = n.div_ceil(4).max(1);
        for (k, p) in b.observed.iter().enumerate() {
            if k + 1 == n {
                c.polygon(&footprint_px(&ax, p, b.size_m), &Stroke::solid(col, 2.0));
            } else if (k + 1) % every == 0 {
                c.polygon(
                    &footprint_px(&ax, p, b.size_m),
                    &Stroke::solid(lighten(col, 0.5), 1.0),
                );
            }
        }
        let path: Vec<[f64; 2]> = std::iter::once(&b.start)
            .chain(&b.observed)
            .map(|p| ax.to_px([p.x_m, p.y_m]))
            .collect();
        c.polyline(&path, &Stroke::solid(col, 3.0));
        for p in &path[1..] {
            c.dot(*p, 8.0, col);
        }
    }
    for b in &input.boxes {
        let col = box_colour(b.id);
        label(&mut c, b.id, ax.to_px([b.start.x_m, b.start.y_m]), col);
        let g = ax.to_px([b.goal.x_m, b.goal.y_m]);
        label(&mut c, b.id, [g[0], g[1] - 18.0], col);
    }
    c.set_clip(None);
    c.text("TOP VIEW: BOX PATHS", [PATHS_AREA.x0, 16], 3, INK);

    let mut entries: Vec<LegendEntry> = input
        .boxes
        .iter()
        .map(|b| LegendEntry {
            stroke: Stroke::solid(box_colour(b.id), 4.0),
            dot: false,
            label: format!("BOX {}", b.id),
        })
        .collect();
    let grey = [90, 90, 90];
    entries.extend([
        LegendEntry {
            stroke: Stroke::solid(grey, 1.0),
            dot: false,
            label: "START".into(),
        },
        LegendEntry {
            stroke: Stroke::dashed(grey, 3.0, 9.0, 6.0),
            dot: false,
            label: "GOAL".into(),
        },
        LegendEntry {
            stroke: Stroke::solid(grey, 3.0),
            dot: true,
            label: "OBSERVED".into(),
        },
        LegendEntry {
            stroke: Stroke::solid(grey, 2.0),
            dot: false,
            label: "FINAL POSE".into(),
        },
        LegendEntry {
            stroke: Stroke::dashed(grey, 2.0, 10.0, 6.0),
            dot: true,
            label: "FIRST PLAN".into(),
        },
        LegendEntry {
            stroke: Stroke::dashed(lighten(grey, 0.35), 2.0, 2.0, 5.0),
            dot: true,
            label: "REPLANS".into(),
        },
    ]);
    legend(&mut c, [PATHS_AREA.x1 + 30, PATHS_AREA.y0], &entries);
    Ok(c.into_image())
}

/// Writes the top view of `input` to `path` (PNG, [`PATHS_SIZE_PX`]): the table, the arm's base
/// (when near the table), each box's start outline (thin), goal outline (dashed), observed
/// centre path (thick, a dot per push, outlines every few pushes, the final pose solid), the
/// planned centre paths (first plan dashed, replans dotted), ids, axes in metres and a legend.
///
/// # Errors
/// [`ReportError::Empty`] without boxes, [`ReportError::BadTable`], [`ReportError::NotFinite`]
/// for any NaN or infinite number, [`ReportError::Write`].
pub fn write_paths_png(path: &Path, input: &PathsInput) -> Result<(), ReportError> {
    save(&render_paths(input)?, path)
}

// ---------------------------------------------------------------------------------------------
// Learning
// ---------------------------------------------------------------------------------------------

/// What the learner knew after one push of a box.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LearningPoint {
    /// Push number of the box, from 1.
    pub push: usize,
    /// Estimate of `c` after the push, m.
    pub c_m: f64,
    /// One standard deviation of `c`, m, when the estimator has one.
    pub c_std_m: Option<f64>,
    /// Position error of the prediction made before the push, m.
    pub error_m: f64,
    /// Heading error of that prediction, rad.
    pub error_rad: f64,
    /// The box-table friction estimate and its log standard deviation, for an estimator that
    /// learns it (the load-shifted Coulomb model): when every point has it, the first panel
    /// shows it instead of `c` (that estimator's `c` is a per-push equivalent, not its state).
    pub mu: Option<(f64, f64)>,
}

impl From<&PushRecord> for LearningPoint {
    fn from(r: &PushRecord) -> Self {
        Self {
            push: r.push,
            c_m: r.c_m,
            c_std_m: r.c_std_m,
            error_m: r.prediction_error_m,
            error_rad: r.prediction_error_rad,
            mu: r.mu.zip(r.mu_log_std),
        }
    }
}

/// The learning record of one box.
#[derive(Debug, Clone, PartialEq)]
pub struct BoxLearning {
    /// Box id (its colour).
    pub id: usize,
    /// One point per push, in push order.
    pub points: Vec<LearningPoint>,
}

/// What the learning picture shows.
#[derive(Debug, Clone, PartialEq)]
pub struct LearningInput {
    /// The boxes (boxes without points are left out of the panels but kept in the legend).
    pub boxes: Vec<BoxLearning>,
}

/// Size of the learning picture, pixels.
pub const LEARNING_SIZE_PX: [u32; 2] = [1150, 1000];

fn check_learning(input: &LearningInput) -> Result<(), ReportError> {
    const P: &str = "learning";
    if input.boxes.iter().all(|b| b.points.is_empty()) {
        return Err(ReportError::Empty {
            picture: P,
            what: "no push records",
        });
    }
    for b in &input.boxes {
        for p in &b.points {
            let (id, k) = (b.id, p.push);
            // With a friction estimate the c of a push may be absent (NaN: that push would
            // tip the box at the estimate); it is not drawn then.
            let (mu, mu_std) = p.mu.unwrap_or((1.0, 0.0));
            let c = if p.mu.is_some() { 0.0 } else { p.c_m };
            check_values(
                P,
                || format!("box {id} push {k} (c or mu, std, errors)"),
                &[
                    c,
                    p.c_std_m.unwrap_or(0.0),
                    mu,
                    mu_std,
                    p.error_m,
                    p.error_rad,
                ],
            )?;
        }
    }
    Ok(())
}

/// `[lo, hi]` of `values` with 8 % padding (from 0 with `from_zero`).
fn data_range(values: impl Iterator<Item = f64>, from_zero: bool) -> [f64; 2] {
    let (mut lo, mut hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| {
        (l.min(v), h.max(v))
    });
    if from_zero {
        lo = lo.min(0.0);
    }
    if !(lo.is_finite() && hi.is_finite()) {
        return [0.0, 1.0];
    }
    if hi - lo < 1e-9 {
        // A flat series: one unit (mm or degree) either side, not below zero when counted
        // from it.
        let d = (0.1 * hi.abs()).max(1.0);
        let lo = if from_zero && lo >= 0.0 { 0.0 } else { lo - d };
        return [lo, hi + d];
    }
    let pad = 0.08 * (hi - lo);
    hi += pad;
    if !from_zero || lo < 0.0 {
        lo -= pad;
    }
    [lo, hi]
}

/// One panel of the learning picture.
struct Panel<'a> {
    area: PxRect,
    title: &'a str,
    y_label: &'a str,
    /// The value plotted, in the panel's unit.
    value: fn(&LearningPoint) -> f64,
    /// The band half-width, in the panel's unit.
    band: Option<fn(&LearningPoint) -> Option<f64>>,
    from_zero: bool,
}

fn draw_panel(c: &mut Canvas, input: &LearningInput, x: [f64; 2], panel: &Panel<'_>) {
    let values = input.boxes.iter().flat_map(|b| {
        b.points.iter().flat_map(|p| {
            let v = (panel.value)(p);
            let s = panel.band.and_then(|f| f(p)).unwrap_or(0.0);
            [v - s, v + s]
        })
    });
    let y = data_range(values, panel.from_zero);
    let ax = Axes::new(panel.area, x, y);
    let x_ticks = ((x[1] - x[0]).round() as usize + 1).clamp(2, 12);
    ax.draw(c, x_ticks, 6, "PUSH NUMBER", panel.y_label);
    c.text(panel.title, [panel.area.x0, panel.area.y0 - 24], 2, INK);
    c.set_clip(Some(panel.area));
    for b in &input.boxes {
        let col = box_colour(b.id);
        if let Some(band) = panel.band {
            // Contiguous runs of points with a std, each filled as one polygon.
            for run in b
                .points
                .chunk_by(|a, b| band(a).is_some() == band(b).is_some())
                .filter(|r| band(&r[0]).is_some())
            {
                let up = run
                    .iter()
                    .map(|p| ax.to_px([p.push as f64, (panel.value)(p) + band(p).unwrap_or(0.0)]));
                let down = run
                    .iter()
                    .rev()
                    .map(|p| ax.to_px([p.push as f64, (panel.value)(p) - band(p).unwrap_or(0.0)]));
                let poly: Vec<[f64; 2]> = up.chain(down).collect();
                if run.len() == 1 {
                    c.line(
                        poly[0],
                        poly[1],
                        &Stroke::solid(lighten(col, 0.6), 9.0),
                        0.0,
                    );
                } else {
                    c.fill_polygon(&poly, col, 0.18);
                }
            }
        }
        let pts: Vec<[f64; 2]> = b
            .points
            .iter()
            .map(|p| ax.to_px([p.push as f64, (panel.value)(p)]))
            .collect();
        c.polyline(&pts, &Stroke::solid(col, 2.0));
        for p in &pts {
            c.dot(*p, 7.0, col);
        }
    }
    c.set_clip(None);
}

/// The learning picture of `input` as an image of [`LEARNING_SIZE_PX`].
///
/// # Errors
/// As [`write_learning_png`], except for writing.
pub fn render_learning(input: &LearningInput) -> Result<RgbImage, ReportError> {
    check_learning(input)?;
    let mut c = Canvas::new(LEARNING_SIZE_PX[0], LEARNING_SIZE_PX[1], WHITE);
    let max_push = input
        .boxes
        .iter()
        .flat_map(|b| b.points.iter().map(|p| p.push))
        .max()
        .unwrap_or(1)
        .max(1);
    let min_push = input
        .boxes
        .iter()
        .flat_map(|b| b.points.iter().map(|p| p.push))
        .min()
        .unwrap_or(1)
        .min(max_push);
    let x = [min_push as f64 - 0.5, max_push as f64 + 0.5];
    let (x0, x1) = (130, 800);
    let first = PxRect {
        x0,
        y0: 80,
        x1,
        y1: 320,
    };
    let friction = input
        .boxes
        .iter()
        .flat_map(|b| &b.points)
        .all(|p| p.mu.is_some());
    let panels = [
        if friction {
            Panel {
                area: first,
                title: "FRICTION ESTIMATE (MU), BAND \u{b1}1 STD",
                y_label: "MU",
                value: |p| p.mu.map_or(f64::NAN, |m| m.0),
                // The log standard deviation through d mu = mu d ln mu.
                band: Some(|p| p.mu.map(|m| m.0 * m.1)),
                from_zero: false,
            }
        } else {
            Panel {
                area: first,
                title: "C ESTIMATE (MM), BAND \u{b1}1 STD",
                y_label: "C (MM)",
                value: |p| p.c_m * 1e3,
                band: Some(|p| p.c_std_m.map(|s| s * 1e3)),
                from_zero: false,
            }
        },
        Panel {
            area: PxRect {
                x0,
                y0: 400,
                x1,
                y1: 620,
            },
            title: "POSITION PREDICTION ERROR (MM)",
            y_label: "ERROR (MM)",
            value: |p| p.error_m * 1e3,
            band: None,
            from_zero: true,
        },
        Panel {
            area: PxRect {
                x0,
                y0: 700,
                x1,
                y1: 920,
            },
            title: "HEADING PREDICTION ERROR (DEG)",
            y_label: "ERROR (DEG)",
            value: |p| p.error_rad.to_degrees(),
            band: None,
            from_zero: true,
        },
    ];
    for p in &panels {
        draw_panel(&mut c, input, x, p);
    }
    c.text("LEARNING PER PUSH", [x0, 16], 3, INK);
    let mut entries: Vec<LegendEntry> = input
        .boxes
        .iter()
        .map(|b| LegendEntry {
            stroke: Stroke::solid(box_colour(b.id), 2.0),
            dot: true,
            label: if b.points.is_empty() {
                format!("BOX {} (NO PUSHES)", b.id)
            } else {
                format!("BOX {}", b.id)
            },
        })
        .collect();
    if input
        .boxes
        .iter()
        .any(|b| b.points.iter().any(|p| p.c_std_m.is_some()))
    {
        entries.push(LegendEntry {
            stroke: Stroke::solid(lighten([90, 90, 90], 0.7), 12.0),
            dot: false,
            label: "\u{b1}1 STD".into(),
        });
    }
    legend(&mut c, [x1 + 30, 80], &entries);
    Ok(c.into_image())
}

/// Writes the learning picture of `input` to `path` (PNG, [`LEARNING_SIZE_PX`]): three panels
/// against the push number, the estimate of `c` (mm, with its +-1 std band where the estimator
/// gives one), the position prediction error (mm) and the heading prediction error (degrees);
/// one colour per box, a legend with the box ids.
///
/// # Errors
/// [`ReportError::Empty`] when no box has a point, [`ReportError::NotFinite`] for any NaN or
/// infinite number, [`ReportError::Write`].
pub fn write_learning_png(path: &Path, input: &LearningInput) -> Result<(), ReportError> {
    save(&render_learning(input)?, path)
}

// ---------------------------------------------------------------------------------------------
// Camera
// ---------------------------------------------------------------------------------------------

/// Colour of the goal footprints in the camera picture.
pub const CAMERA_GOAL_COLOUR: [u8; 3] = [255, 40, 200];
/// Colour of the observed footprints in the camera picture.
pub const CAMERA_OBSERVED_COLOUR: [u8; 3] = [0, 230, 0];
/// Colour of the ids of observed boxes.
pub const CAMERA_ID_COLOUR: [u8; 3] = [255, 230, 0];

/// The top face of a box of `size_m` (l, b, h) at `pose`, projected; `None` when a corner does
/// not project (or projects to a non-finite point).
fn project_top(
    project: &dyn Fn([f64; 3]) -> Option<[f64; 2]>,
    pose: &PlanarPose,
    size_m: [f64; 3],
) -> Option<[[f64; 2]; 4]> {
    let (hl, hb) = (0.5 * size_m[0], 0.5 * size_m[1]);
    let mut out = [[0.0; 2]; 4];
    for (o, c) in out
        .iter_mut()
        .zip([[hl, hb], [-hl, hb], [-hl, -hb], [hl, -hb]])
    {
        let p = pose.transform_point(c);
        let q = project([p[0], p[1], size_m[2]])?;
        if !(q[0].is_finite() && q[1].is_finite()) {
            return None;
        }
        *o = q;
    }
    Some(out)
}

fn check_boxes(what: &str, boxes: &[(PlanarPose, [f64; 3])]) -> Result<(), ReportError> {
    const P: &str = "camera";
    for (i, (pose, size)) in boxes.iter().enumerate() {
        check_pose(P, || format!("{what} {i} pose"), pose)?;
        check_values(P, || format!("{what} {i} size"), size)?;
    }
    Ok(())
}

/// The camera picture as an image of the frame's size.
///
/// # Errors
/// As [`write_camera_png`], except for writing.
pub fn render_camera(
    frame: &GrayImage,
    project: &dyn Fn([f64; 3]) -> Option<[f64; 2]>,
    boxes: &[(PlanarPose, [f64; 3])],
    goals: &[(PlanarPose, [f64; 3])],
) -> Result<RgbImage, ReportError> {
    if frame.width() == 0 || frame.height() == 0 {
        return Err(ReportError::Empty {
            picture: "camera",
            what: "the frame has no pixels",
        });
    }
    check_boxes("observed box", boxes)?;
    check_boxes("goal", goals)?;
    let rgb = image::DynamicImage::ImageLuma8(frame.clone()).to_rgb8();
    let mut c = Canvas::from_image(rgb);
    let centre = |q: &[[f64; 2]; 4]| {
        [
            0.25 * q.iter().map(|p| p[0]).sum::<f64>(),
            0.25 * q.iter().map(|p| p[1]).sum::<f64>(),
        ]
    };
    // Ids in scale-2 digits with a black outline, so they read on any background.
    let id_at = |c: &mut Canvas, id: usize, p: [f64; 2], colour: [u8; 3]| {
        let s = id.to_string();
        let w = text_width(&s, 2);
        let at = [p[0].round() as i64 - w / 2, p[1].round() as i64 - 7];
        for (dx, dy) in [
            (-1, 0),
            (1, 0),
            (0, -1),
            (0, 1),
            (-1, -1),
            (1, 1),
            (-1, 1),
            (1, -1),
        ] {
            c.text(&s, [at[0] + dx, at[1] + dy], 2, [0, 0, 0]);
        }
        c.text(&s, at, 2, colour);
    };
    // Goal ids sit above the goal outline (the observed box's id takes the centre once the box
    // is there).
    for (id, (pose, size)) in goals.iter().enumerate() {
        if let Some(q) = project_top(project, pose, *size) {
            c.polygon(&q, &Stroke::solid(CAMERA_GOAL_COLOUR, 2.0));
            let top = q.iter().fold(q[0], |a, p| if p[1] < a[1] { *p } else { a });
            id_at(&mut c, id, [top[0], top[1] - 12.0], CAMERA_GOAL_COLOUR);
        }
    }
    for (id, (pose, size)) in boxes.iter().enumerate() {
        if let Some(q) = project_top(project, pose, *size) {
            c.polygon(&q, &Stroke::solid(CAMERA_OBSERVED_COLOUR, 2.0));
            id_at(&mut c, id, centre(&q), CAMERA_ID_COLOUR);
        }
    }
    // A key in the corner: which colour is which.
    let h = i64::from(frame.height());
    let key = [
        (CAMERA_OBSERVED_COLOUR, "OBSERVED"),
        (CAMERA_GOAL_COLOUR, "GOAL"),
    ];
    for (k, (colour, text)) in key.iter().enumerate() {
        let y = h - 20 - 18 * k as i64;
        c.fill_rect(
            PxRect {
                x0: 6,
                y0: y - 3,
                x1: 14 + 24 + text_width(text, 2) + 4,
                y1: y + 16,
            },
            [0, 0, 0],
        );
        c.line(
            [10.0, y as f64 + 6.0],
            [32.0, y as f64 + 6.0],
            &Stroke::solid(*colour, 3.0),
            0.0,
        );
        c.text(text, [38, y], 2, *colour);
    }
    Ok(c.into_image())
}

/// Writes the camera frame in colour to `path` (PNG, the frame's size) with the top faces of the
/// goal footprints (`goals`, pose and size `[l, b, h]`, ids in order) in
/// [`CAMERA_GOAL_COLOUR`] and of the observed boxes in [`CAMERA_OBSERVED_COLOUR`], each with
/// its id (like the paper's Fig. 8). `project` maps a world point (m) to pixel coordinates
/// (`[u, v]`, `u` right, `v` down), `None` when it does not project; a box with a corner that
/// does not project is left out.
///
/// # Errors
/// [`ReportError::Empty`] for a frame without pixels, [`ReportError::NotFinite`] for a NaN or
/// infinite pose or size, [`ReportError::Write`].
pub fn write_camera_png(
    path: &Path,
    frame: &GrayImage,
    project: &dyn Fn([f64; 3]) -> Option<[f64; 2]>,
    boxes: &[(PlanarPose, [f64; 3])],
    goals: &[(PlanarPose, [f64; 3])],
) -> Result<(), ReportError> {
    save(&render_camera(frame, project, boxes, goals)?, path)
}
