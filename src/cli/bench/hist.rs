//! Latency distributions of the benchmarks (`slp bench ipc`, `loop`, `e2e`): nearest-rank
//! percentiles, and one histogram picture per distribution (`--report DIR`).
//!
//! A picture is [`WIDTH`] x [`HEIGHT`] pixels: counts on y, microseconds on x on a log scale
//! (30 bins a decade) when every sample is positive, on a linear scale (60 bins) otherwise (a
//! signed difference), with dashed markers at p50, p90, p99, p99.9 and the max, labelled above
//! the plot and listed with their values in the legend.

use std::path::{Path, PathBuf};

use image::RgbImage;
use serde::Serialize;

use crate::cli::plot::{
    Axes, Canvas, INK, LegendEntry, PALETTE, PxRect, Stroke, WHITE, legend, lighten, nice_ticks,
    text_width,
};

/// Picture width, pixels.
pub const WIDTH: u32 = 960;
/// Picture height, pixels.
pub const HEIGHT: u32 = 540;

/// A distribution's figures, microseconds (nearest-rank percentiles).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Summary {
    /// Samples.
    pub samples: usize,
    /// Smallest.
    pub min_us: f64,
    /// Median.
    pub p50_us: f64,
    /// 90th percentile.
    pub p90_us: f64,
    /// 99th percentile.
    pub p99_us: f64,
    /// 99.9th percentile.
    pub p999_us: f64,
    /// Largest.
    pub max_us: f64,
    /// Mean.
    pub mean_us: f64,
}

pub use slp_hal::math::percentile;

impl Summary {
    /// The figures of `samples_us` (in any order; non-finite samples are ignored).
    #[must_use]
    pub fn of(samples_us: &[f64]) -> Self {
        let mut s: Vec<f64> = samples_us
            .iter()
            .copied()
            .filter(|v| v.is_finite())
            .collect();
        s.sort_by(f64::total_cmp);
        let n = s.len();
        Self {
            samples: n,
            min_us: s.first().copied().unwrap_or(0.0),
            p50_us: percentile(&s, 0.5),
            p90_us: percentile(&s, 0.9),
            p99_us: percentile(&s, 0.99),
            p999_us: percentile(&s, 0.999),
            max_us: s.last().copied().unwrap_or(0.0),
            mean_us: if n == 0 {
                0.0
            } else {
                s.iter().sum::<f64>() / n as f64
            },
        }
    }

    /// The figures of nanosecond samples.
    #[must_use]
    pub fn of_ns(samples_ns: &[u64]) -> Self {
        Self::of(&us_of(samples_ns))
    }
}

/// Nanoseconds to microseconds.
#[must_use]
pub fn us_of(samples_ns: &[u64]) -> Vec<f64> {
    samples_ns.iter().map(|v| *v as f64 / 1e3).collect()
}

/// One distribution to draw.
#[derive(Debug, Clone, PartialEq)]
pub struct Distribution {
    /// File stem (made file-safe by [`file_stem`]).
    pub name: String,
    /// Title above the plot.
    pub title: String,
    /// The samples, microseconds.
    pub samples_us: Vec<f64>,
}

impl Distribution {
    /// A distribution named `name`, titled `title`.
    #[must_use]
    pub fn new(name: &str, title: &str, samples_us: Vec<f64>) -> Self {
        Self {
            name: name.to_owned(),
            title: title.to_owned(),
            samples_us,
        }
    }
}

/// Why a picture could not be written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum HistError {
    /// The directory could not be created.
    #[error("cannot create {}: {message}", dir.display())]
    Dir {
        /// The directory.
        dir: PathBuf,
        /// The OS error.
        message: String,
    },
    /// The PNG could not be written.
    #[error("cannot write {}: {message}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// The encoder's or OS error.
        message: String,
    },
}

/// `name` as a file stem: lower-case ASCII letters, digits, `-` and `_`, runs of anything else
/// as one `-`.
#[must_use]
pub fn file_stem(name: &str) -> String {
    let mut out = String::new();
    for ch in name.chars() {
        let c = ch.to_ascii_lowercase();
        if c.is_ascii_alphanumeric() || c == '_' {
            out.push(c);
        } else if !out.ends_with('-') {
            out.push('-');
        }
    }
    let t = out.trim_matches('-');
    if t.is_empty() {
        "histogram".to_owned()
    } else {
        t.to_owned()
    }
}

/// Writes one `<stem>.png` per distribution into `dir` (created if missing); returns the paths.
///
/// # Errors
/// [`HistError`] for the first directory or file that cannot be written.
pub fn write_all(dir: &Path, dists: &[Distribution]) -> Result<Vec<PathBuf>, HistError> {
    std::fs::create_dir_all(dir).map_err(|e| HistError::Dir {
        dir: dir.to_owned(),
        message: e.to_string(),
    })?;
    let mut out = Vec::with_capacity(dists.len());
    for d in dists {
        let path = dir.join(format!("{}.png", file_stem(&d.name)));
        render(&d.title, &d.samples_us)
            .save_with_format(&path, image::ImageFormat::Png)
            .map_err(|e| HistError::Write {
                path: path.clone(),
                message: e.to_string(),
            })?;
        out.push(path);
    }
    Ok(out)
}

/// How x is scaled.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Scale {
    /// log10 of microseconds.
    Log,
    /// Microseconds.
    Linear,
}

impl Scale {
    fn map(self, us: f64) -> f64 {
        match self {
            Self::Log => us.log10(),
            Self::Linear => us,
        }
    }
}

/// The x range (in mapped units) and the scale for `s` (finite samples, at least one): log
/// unless a sample is negative (or none is positive). A linear
/// range stops short of a far tail (beyond p99 + 4 (p99 - p50)) so the bulk stays readable.
fn x_range(s: &[f64], sum: &Summary) -> (Scale, [f64; 2]) {
    let lo = s.iter().copied().fold(f64::INFINITY, f64::min);
    let mut hi = s.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let lo_pos = s
        .iter()
        .copied()
        .filter(|v| *v > 0.0)
        .fold(f64::INFINITY, f64::min);
    if lo < 0.0 || hi <= 0.0 {
        let cut = sum.p99_us + 4.0 * (sum.p99_us - sum.p50_us).max(1.0);
        hi = hi.min(cut);
    }
    if lo >= 0.0 && hi > 0.0 {
        // Zeros go to the first bin; nothing below 0.01 us gets a decade of its own.
        let a = lo_pos.log10().floor().max(-2.0);
        let b = hi.log10().ceil().max(a + 1.0);
        (Scale::Log, [a, b])
    } else {
        let span = (hi - lo).max(1.0);
        let (t, step) = nice_ticks(lo - 0.02 * span, hi + 0.02 * span, 8);
        match (t.first(), t.last()) {
            (Some(f), Some(l)) => (Scale::Linear, [f - step, l + step]),
            _ => (Scale::Linear, [lo - 1.0, hi + 1.0]),
        }
    }
}

/// A log-axis tick label: 1, 20, 500, 1k, 20k, 1M.
fn tick_us(us: f64) -> String {
    if us >= 1e6 {
        format!("{}M", (us / 1e6).round())
    } else if us >= 1e3 {
        format!("{}k", (us / 1e3).round())
    } else if us >= 1.0 {
        format!("{}", us.round())
    } else {
        format!("{us}")
    }
}

/// A compact figure for a label: 3 significant digits.
fn fig(us: f64) -> String {
    let a = us.abs();
    if a >= 100.0 {
        format!("{us:.0}")
    } else if a >= 10.0 {
        format!("{us:.1}")
    } else {
        format!("{us:.2}")
    }
}

/// The histogram picture of `samples_us` titled `title`.
#[must_use]
pub fn render(title: &str, samples_us: &[f64]) -> RgbImage {
    let mut c = Canvas::new(WIDTH, HEIGHT, WHITE);
    let s: Vec<f64> = samples_us
        .iter()
        .copied()
        .filter(|v| v.is_finite())
        .collect();
    let sum = Summary::of(&s);
    c.text(title, [20, 14], 2, INK);
    let mut n = format!("n = {}, mean {} us", sum.samples, fig(sum.mean_us));
    let area = PxRect {
        x0: 110,
        y0: 130,
        x1: WIDTH as i64 - 250,
        y1: HEIGHT as i64 - 70,
    };
    if s.is_empty() {
        c.text(&n, [20, 40], 2, INK);
        c.text("no samples", [area.x0 + 20, area.y0 + 20], 2, INK);
        return c.into_image();
    }
    let (scale, xr) = x_range(&s, &sum);
    let beyond = s.iter().filter(|v| scale.map(**v) > xr[1]).count();
    let below = s
        .iter()
        .filter(|v| {
            let m = scale.map(**v);
            m.is_nan() || m < xr[0]
        })
        .count();
    let (counts, width) = bin_counts(&s, scale, xr);
    if below > 0 {
        n.push_str(&format!(
            ", {below} at or below the left edge in the first bin"
        ));
    }
    if beyond > 0 {
        n.push_str(&format!(
            ", {beyond} beyond the right edge (up to {} us)",
            fig(sum.max_us)
        ));
    }
    c.text(&n, [20, 40], 2, INK);
    let top = counts.iter().copied().max().unwrap_or(1).max(1) as f64;
    let (yt, ystep) = nice_ticks(0.0, top * 1.08, 6);
    let ymax = yt
        .last()
        .map_or(top * 1.1, |l| if *l >= top * 1.05 { *l } else { l + ystep });
    let axes = Axes::new(area, xr, [0.0, ymax]);
    axes.draw(&mut c, 0, 6, "", "samples");
    draw_x_ticks(&mut c, &axes, area, scale, xr);
    draw_bars(&mut c, &axes, area, &counts, xr[0], width);
    let entries = draw_markers(&mut c, &axes, area, scale, xr, &sum);
    // The legend right of the plot, values in us.
    let r = legend(&mut c, [area.x1 + 20, area.y0], &entries);
    c.text("microseconds", [r.x0, r.y1 + 8], 2, INK);
    c.into_image()
}

/// The bin counts of `s` over the x range `xr` (30 bins a decade on a log scale, 60 on a
/// linear one; samples at or below the left edge in the first bin, beyond the right edge in
/// none) and the bin width in mapped units.
fn bin_counts(s: &[f64], scale: Scale, xr: [f64; 2]) -> (Vec<u64>, f64) {
    let bins = match scale {
        Scale::Log => ((xr[1] - xr[0]) * 30.0).round().max(1.0) as usize,
        Scale::Linear => 60,
    };
    let width = (xr[1] - xr[0]) / bins as f64;
    let mut counts = vec![0u64; bins];
    for v in s {
        let k = ((scale.map(*v) - xr[0]) / width).floor();
        if k >= bins as f64 {
            continue;
        }
        let k = if k.is_finite() && k > 0.0 {
            (k as usize).min(bins - 1)
        } else {
            0
        };
        counts[k] += 1;
    }
    (counts, width)
}

/// The x ticks, their grid lines and labels, and the x axis's title.
fn draw_x_ticks(c: &mut Canvas, axes: &Axes, area: PxRect, scale: Scale, xr: [f64; 2]) {
    let ink = Stroke::solid(INK, 1.0);
    let grid = Stroke::solid(crate::cli::plot::GRID, 1.0);
    let mut ticks: Vec<(f64, Option<String>)> = Vec::new();
    match scale {
        Scale::Log => {
            let (a, b) = (xr[0] as i64, xr[1] as i64);
            // Label the 2 and 5 of a decade only when a decade is wide enough.
            let minor_labels = axes.px_per_x() >= 170.0;
            for d in a..=b {
                let base = 10f64.powi(d as i32);
                ticks.push((d as f64, Some(tick_us(base))));
                if d < b {
                    for m in [2.0f64, 5.0] {
                        ticks.push(((base * m).log10(), minor_labels.then(|| tick_us(base * m))));
                    }
                }
            }
        }
        Scale::Linear => {
            let (t, step) = nice_ticks(xr[0], xr[1], 9);
            for v in t {
                ticks.push((v, Some(crate::cli::plot::tick_label(v, step))));
            }
        }
    }
    for (v, label) in &ticks {
        let px = axes.to_px([*v, 0.0])[0];
        c.set_clip(Some(area));
        c.line([px, area.y0 as f64], [px, area.y1 as f64], &grid, 0.0);
        c.set_clip(None);
        c.line([px, area.y1 as f64], [px, area.y1 as f64 + 6.0], &ink, 0.0);
        if let Some(l) = label {
            let w = text_width(l, 2);
            c.text(l, [px.round() as i64 - w / 2, area.y1 + 10], 2, INK);
        }
    }
    let x_label = match scale {
        Scale::Log => "microseconds (log scale)",
        Scale::Linear => "microseconds",
    };
    let w = text_width(x_label, 2);
    c.text(
        x_label,
        [(area.x0 + area.x1) / 2 - w / 2, area.y1 + 36],
        2,
        INK,
    );
}

/// The bars of `counts`, bin `k` from `left + k width` (mapped units).
fn draw_bars(c: &mut Canvas, axes: &Axes, area: PxRect, counts: &[u64], left: f64, width: f64) {
    let bar = PALETTE[0];
    c.set_clip(Some(area));
    for (k, n) in counts.iter().enumerate() {
        if *n == 0 {
            continue;
        }
        let a = axes.to_px([left + k as f64 * width, 0.0]);
        let b = axes.to_px([left + (k + 1) as f64 * width, *n as f64]);
        let (x0, x1) = (
            a[0].round() as i64,
            (b[0].round() as i64 - 1).max(a[0].round() as i64),
        );
        let (y0, y1) = (b[1].round() as i64, area.y1);
        c.fill_rect(PxRect { x0, y0, x1, y1 }, lighten(bar, 0.35));
        c.polygon(
            &[
                [x0 as f64, y1 as f64],
                [x0 as f64, y0 as f64],
                [x1 as f64, y0 as f64],
                [x1 as f64, y1 as f64],
            ],
            &Stroke::solid(bar, 1.0),
        );
    }
    c.set_clip(None);
}

/// The percentile and maximum markers, labelled above the plot on staggered rows; their
/// legend entries.
fn draw_markers(
    c: &mut Canvas,
    axes: &Axes,
    area: PxRect,
    scale: Scale,
    xr: [f64; 2],
    sum: &Summary,
) -> Vec<LegendEntry> {
    let marks = [
        ("p50", sum.p50_us, PALETTE[2]),
        ("p90", sum.p90_us, PALETTE[4]),
        ("p99", sum.p99_us, PALETTE[1]),
        ("p99.9", sum.p999_us, PALETTE[3]),
        ("max", sum.max_us, INK),
    ];
    let mut entries = Vec::new();
    let mut last_px = f64::NEG_INFINITY;
    let mut labels: Vec<(String, f64, [u8; 3])> = Vec::new();
    for (name, v, colour) in marks {
        let st = Stroke::dashed(colour, 2.0, 6.0, 4.0);
        let off_right = scale.map(v) > xr[1];
        let px = axes.to_px([scale.map(v).clamp(xr[0], xr[1]), 0.0])[0];
        let name = if off_right {
            format!("{name}>")
        } else {
            name.to_owned()
        };
        let name = name.as_str();
        if !off_right {
            c.set_clip(Some(area));
            c.line([px, area.y0 as f64], [px, area.y1 as f64], &st, 0.0);
            c.set_clip(None);
        }
        entries.push(LegendEntry {
            stroke: st,
            dot: false,
            label: format!("{} {}", name.trim_end_matches('>'), fig(v)),
        });
        // Markers on one pixel share a label.
        match labels.last_mut() {
            Some(l) if (px - last_px).abs() < 2.0 => {
                l.0.push('=');
                l.0.push_str(name);
            }
            _ => labels.push((name.to_owned(), px, colour)),
        }
        last_px = px;
    }
    let mut last_right = [i64::MIN; 3];
    for (name, px, colour) in &labels {
        let w = text_width(name, 2);
        let x = (px.round() as i64 - w / 2).clamp(area.x0, area.x1 - w);
        // The first row whose last label ends left of this one.
        let row = (0..3).find(|r| last_right[*r] + 8 <= x).unwrap_or(2);
        last_right[row] = x + w;
        let y = area.y0 - 18 - 18 * row as i64;
        c.line(
            [*px, (y + 16) as f64],
            [*px, area.y0 as f64],
            &Stroke::solid(*colour, 1.0),
            0.0,
        );
        c.text(name, [x, y], 2, *colour);
    }
    entries
}

/// Writes the histograms of `dists` into `dir` if given, naming each file on stderr unless
/// `quiet` (`slp bench <bench>: wrote ...`); the exit code 3 when that fails.
///
/// # Errors
/// Exit code 3, the failure said on stderr.
pub(super) fn write_report(
    dir: Option<&Path>,
    dists: &[Distribution],
    quiet: bool,
    bench: &str,
) -> Result<(), std::process::ExitCode> {
    let Some(dir) = dir else {
        return Ok(());
    };
    match write_all(dir, dists) {
        Ok(paths) => {
            if !quiet {
                for p in paths {
                    eprintln!("slp bench {bench}: wrote {}", p.display());
                }
            }
            Ok(())
        }
        Err(e) => {
            eprintln!("slp bench {bench}: {e}");
            Err(std::process::ExitCode::from(3))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_are_nearest_rank() {
        let v: Vec<f64> = (1..=1000).map(f64::from).collect();
        let s = Summary::of(&v);
        assert_eq!(s.samples, 1000);
        assert_eq!(
            (s.p50_us, s.p90_us, s.p99_us, s.p999_us),
            (500.0, 900.0, 990.0, 999.0)
        );
        assert_eq!((s.min_us, s.max_us), (1.0, 1000.0));
        assert_eq!(Summary::of(&[]).p50_us, 0.0);
        assert_eq!(Summary::of_ns(&[1500]).max_us, 1.5);
    }

    #[test]
    fn stems_are_file_safe() {
        assert_eq!(
            file_stem("iceoryx2 threads busy joint_state"),
            "iceoryx2-threads-busy-joint_state"
        );
        assert_eq!(file_stem("e2e: HAL -> subscriber"), "e2e-hal-subscriber");
        assert_eq!(file_stem("//"), "histogram");
    }

    #[test]
    fn pictures_have_the_size_and_ink() {
        let log: Vec<f64> = (1..500).map(|i| 3.0 + f64::from(i % 97) * 1.7).collect();
        let signed: Vec<f64> = (0..500).map(|i| f64::from(i % 50) - 20.0).collect();
        for s in [&log, &signed, &vec![], &vec![5.0]] {
            let img = render("title", s);
            assert_eq!(img.dimensions(), (WIDTH, HEIGHT));
            assert!(img.pixels().any(|p| p.0 == INK));
        }
    }
}
