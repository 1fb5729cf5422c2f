//! `pushes.png`: every push of a fitted push log in the paper's style, one panel per push: the
//! box at its start (grey), where it came to rest (green), where the learner predicted it from
//! the box's earlier pushes (red, dashed), and the pusher's path (blue), in the table's frame
//! around the box. `slp learn --report` and `slp learn --from ... --report` draw it.

use std::path::Path;

use image::RgbImage;
use slp_hal::PlanarPose;
use slp_planner::BoxSize;
use slp_planner::geometry::corners;
use slp_planner::push_log::LoggedPush;

use crate::cli::learn_from::FittedPush;
use crate::cli::plot::{Axes, Canvas, INK, LegendEntry, PxRect, Stroke, WHITE, legend};
use crate::cli::report_png::ReportError;

/// Panels per row.
const COLUMNS: usize = 4;
/// One panel's side, px.
const PANEL_PX: i64 = 300;
/// Room above the panels for the legend, px.
const HEADER_PX: i64 = 60;
/// At most this many pushes are drawn (the first ones of the log).
pub const MAX_PANELS: usize = 48;

const START: [u8; 3] = [150, 150, 150];
const OBSERVED: [u8; 3] = [0, 150, 0];
const PREDICTED: [u8; 3] = [210, 30, 30];
const PUSHER: [u8; 3] = [40, 90, 220];

/// One panel: the push's data in a square around its start, end and prediction.
fn panel(c: &mut Canvas, area: PxRect, log: &LoggedPush, fit: &FittedPush) {
    let size = BoxSize::new(log.size.length_m, log.size.breadth_m);
    let start = PlanarPose::from(log.start);
    let observed = PlanarPose::from(fit.observed);
    let predicted = PlanarPose::from(fit.predicted);
    let shapes = [
        corners(&start, size),
        corners(&observed, size),
        corners(&predicted, size),
    ];
    let mut xs: Vec<f64> = shapes.iter().flatten().map(|p| p[0]).collect();
    let mut ys: Vec<f64> = shapes.iter().flatten().map(|p| p[1]).collect();
    xs.extend(log.pusher.path.iter().map(|s| s[1]));
    ys.extend(log.pusher.path.iter().map(|s| s[2]));
    let range = |v: &[f64]| {
        let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        [lo - 0.01, hi + 0.01]
    };
    let inner = PxRect {
        x0: area.x0 + 6,
        y0: area.y0 + 28,
        x1: area.x1 - 6,
        y1: area.y1 - 6,
    };
    let ax = Axes::equal(inner, range(&xs), range(&ys));
    let px = |pts: &[[f64; 2]]| pts.iter().map(|p| ax.to_px(*p)).collect::<Vec<_>>();
    let (x0, y0, x1, y1) = (
        area.x0 as f64,
        area.y0 as f64,
        area.x1 as f64,
        area.y1 as f64,
    );
    c.polygon(
        &[[x0, y0], [x1, y0], [x1, y1], [x0, y1]],
        &Stroke::solid([210, 210, 210], 1.0),
    );
    c.fill_polygon(&px(&shapes[0]), START, 0.35);
    c.polygon(&px(&shapes[0]), &Stroke::solid(START, 1.0));
    c.polygon(&px(&shapes[1]), &Stroke::solid(OBSERVED, 2.0));
    c.polygon(&px(&shapes[2]), &Stroke::dashed(PREDICTED, 2.0, 6.0, 4.0));
    let path: Vec<[f64; 2]> = log.pusher.path.iter().map(|s| [s[1], s[2]]).collect();
    c.polyline(&px(&path), &Stroke::solid(PUSHER, 1.0));
    if let Some(last) = path.last() {
        c.dot(ax.to_px(*last), 5.0, PUSHER);
    }
    // Box, push, prediction error; short enough for the panel at the font's scale 2.
    let title = format!(
        "b{} p{} {:.1} mm {:.1} deg",
        fit.box_id,
        fit.push,
        fit.error_m * 1e3,
        fit.error_rad.to_degrees()
    );
    c.text(&title, [area.x0 + 8, area.y0 + 8], 2, INK);
}

/// The picture of `pushes` (the log) as `fitted` (its fit, line by line).
///
/// # Errors
/// No push, or a log and a fit of different lengths.
pub fn render_pushes(
    pushes: &[LoggedPush],
    fitted: &[FittedPush],
) -> Result<RgbImage, ReportError> {
    if pushes.len() != fitted.len() || pushes.is_empty() {
        return Err(ReportError::Empty {
            picture: "pushes",
            what: "pushes with one fit each",
        });
    }
    let n = pushes.len().min(MAX_PANELS);
    let rows = n.div_ceil(COLUMNS);
    let w = COLUMNS as i64 * PANEL_PX;
    let h = HEADER_PX + rows as i64 * PANEL_PX;
    let mut c = Canvas::new(
        u32::try_from(w).unwrap_or(1200),
        u32::try_from(h).unwrap_or(1200),
        WHITE,
    );
    legend(
        &mut c,
        [8, 8],
        &[
            LegendEntry {
                stroke: Stroke::solid(OBSERVED, 2.0),
                dot: false,
                label: "observed end".into(),
            },
            LegendEntry {
                stroke: Stroke::dashed(PREDICTED, 2.0, 6.0, 4.0),
                dot: false,
                label: "predicted end".into(),
            },
        ],
    );
    legend(
        &mut c,
        [w / 2, 8],
        &[
            LegendEntry {
                stroke: Stroke::solid(START, 6.0),
                dot: false,
                label: "start".into(),
            },
            LegendEntry {
                stroke: Stroke::solid(PUSHER, 1.0),
                dot: true,
                label: "pusher path".into(),
            },
        ],
    );
    for (k, (log, fit)) in pushes.iter().zip(fitted).take(n).enumerate() {
        let (col, row) = ((k % COLUMNS) as i64, (k / COLUMNS) as i64);
        let area = PxRect {
            x0: col * PANEL_PX,
            y0: HEADER_PX + row * PANEL_PX,
            x1: (col + 1) * PANEL_PX - 1,
            y1: HEADER_PX + (row + 1) * PANEL_PX - 1,
        };
        c.set_clip(Some(area));
        panel(&mut c, area, log, fit);
        c.set_clip(None);
    }
    Ok(c.into_image())
}

/// Writes [`render_pushes`] to `path` as PNG.
///
/// # Errors
/// As [`render_pushes`], and the file's write error.
pub fn write_pushes_png(
    path: &Path,
    pushes: &[LoggedPush],
    fitted: &[FittedPush],
) -> Result<(), ReportError> {
    let img = render_pushes(pushes, fitted)?;
    img.save_with_format(path, image::ImageFormat::Png)
        .map_err(|source| ReportError::Write {
            path: path.to_owned(),
            source,
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_log_and_a_fit_of_different_lengths_are_refused() {
        let e = render_pushes(&[], &[]).unwrap_err().to_string();
        assert!(e.starts_with("pushes: "), "{e}");
    }
}
