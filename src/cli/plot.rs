//! A tiny plotting kit for the report pictures: an RGB canvas with thick and dashed lines,
//! translucent fills, markers, a built-in 5 x 7 bitmap font (digits, letters, a few symbols:
//! no font files, nothing from the network), and axes with "nice" ticks.
//!
//! # Pixel convention
//! A pixel position `[u, v]` is in pixels from the image's top-left corner, `u` to the right,
//! `v` down; pixel `(i, j)` is centred on `[i, j]`, so a point is drawn on the pixel
//! `(u.round(), v.round())`.

use image::{Rgb, RgbImage};

/// Distinct colours for boxes 0, 1, ... (cycled), chosen to stay apart on white and on a grey
/// camera frame.
pub const PALETTE: [[u8; 3]; 8] = [
    [31, 119, 180],
    [214, 39, 40],
    [44, 160, 44],
    [148, 103, 189],
    [255, 127, 14],
    [23, 190, 207],
    [140, 86, 75],
    [227, 119, 194],
];

/// Near-black for axes and text.
pub const INK: [u8; 3] = [30, 30, 30];
/// Light grey for grid lines.
pub const GRID: [u8; 3] = [225, 225, 225];
/// White.
pub const WHITE: [u8; 3] = [255, 255, 255];

/// The colour of box `id`.
#[must_use]
pub fn box_colour(id: usize) -> [u8; 3] {
    PALETTE[id % PALETTE.len()]
}

/// `c` mixed with white: `amount` 0 keeps it, 1 gives white.
#[must_use]
pub fn lighten(c: [u8; 3], amount: f64) -> [u8; 3] {
    let a = amount.clamp(0.0, 1.0);
    c.map(|v| (f64::from(v) + (255.0 - f64::from(v)) * a).round() as u8)
}

/// How a line is drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stroke {
    /// Colour.
    pub colour: [u8; 3],
    /// Width, pixels (at least 1).
    pub width_px: f64,
    /// `(on, off)` lengths of a dash pattern, pixels; `None` for a solid line.
    pub dash_px: Option<(f64, f64)>,
}

impl Stroke {
    /// A solid line.
    #[must_use]
    pub const fn solid(colour: [u8; 3], width_px: f64) -> Self {
        Self {
            colour,
            width_px,
            dash_px: None,
        }
    }

    /// A dashed line.
    #[must_use]
    pub const fn dashed(colour: [u8; 3], width_px: f64, on_px: f64, off_px: f64) -> Self {
        Self {
            colour,
            width_px,
            dash_px: Some((on_px, off_px)),
        }
    }
}

/// A pixel rectangle, `x0 <= x <= x1`, `y0 <= y <= y1` (inclusive).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PxRect {
    /// Left.
    pub x0: i64,
    /// Top.
    pub y0: i64,
    /// Right.
    pub x1: i64,
    /// Bottom.
    pub y1: i64,
}

impl PxRect {
    /// Whether the pixel is inside.
    #[must_use]
    pub fn contains(&self, x: i64, y: i64) -> bool {
        x >= self.x0 && x <= self.x1 && y >= self.y0 && y <= self.y1
    }

    /// Width in pixels.
    #[must_use]
    pub fn width(&self) -> i64 {
        self.x1 - self.x0
    }

    /// Height in pixels.
    #[must_use]
    pub fn height(&self) -> i64 {
        self.y1 - self.y0
    }
}

/// An RGB image to draw on, with an optional clip rectangle for lines, fills and markers (text
/// is never clipped).
#[derive(Debug, Clone)]
pub struct Canvas {
    img: RgbImage,
    clip: Option<PxRect>,
}

impl Canvas {
    /// A `width x height` canvas filled with `background`.
    #[must_use]
    pub fn new(width: u32, height: u32, background: [u8; 3]) -> Self {
        Self {
            img: RgbImage::from_pixel(width, height, Rgb(background)),
            clip: None,
        }
    }

    /// A canvas holding `img`.
    #[must_use]
    pub fn from_image(img: RgbImage) -> Self {
        Self { img, clip: None }
    }

    /// The picture.
    #[must_use]
    pub fn image(&self) -> &RgbImage {
        &self.img
    }

    /// The picture, consuming the canvas.
    #[must_use]
    pub fn into_image(self) -> RgbImage {
        self.img
    }

    /// Clips lines, fills and markers to `clip` (or to the image only, with `None`).
    pub fn set_clip(&mut self, clip: Option<PxRect>) {
        self.clip = clip;
    }

    fn inside(&self, x: i64, y: i64) -> bool {
        x >= 0
            && y >= 0
            && x < i64::from(self.img.width())
            && y < i64::from(self.img.height())
            && self.clip.is_none_or(|c| c.contains(x, y))
    }

    /// Sets one pixel (clipped).
    pub fn put(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if self.inside(x, y) {
            self.img.put_pixel(x as u32, y as u32, Rgb(c));
        }
    }

    /// Mixes `c` into one pixel with opacity `alpha` in [0, 1] (clipped).
    pub fn blend(&mut self, x: i64, y: i64, c: [u8; 3], alpha: f64) {
        if self.inside(x, y) {
            let a = alpha.clamp(0.0, 1.0);
            let p = self.img.get_pixel_mut(x as u32, y as u32);
            for (v, &w) in p.0.iter_mut().zip(&c) {
                *v = (f64::from(*v) * (1.0 - a) + f64::from(w) * a).round() as u8;
            }
        }
    }

    /// A brush of `width_px` at `p`: one pixel for widths up to 1, a square of `round(width)`
    /// pixels up to 3 (even lines keep an even thickness whatever their sub-pixel position),
    /// a disc of that diameter beyond.
    fn stamp(&mut self, p: [f64; 2], width_px: f64, c: [u8; 3]) {
        if !(p[0].is_finite() && p[1].is_finite()) {
            return;
        }
        if width_px <= 1.0 {
            self.put(p[0].round() as i64, p[1].round() as i64, c);
            return;
        }
        if width_px <= 3.0 {
            let n = width_px.round() as i64;
            let x0 = (p[0] - 0.5 * n as f64 + 0.5).floor() as i64;
            let y0 = (p[1] - 0.5 * n as f64 + 0.5).floor() as i64;
            for y in y0..y0 + n {
                for x in x0..x0 + n {
                    self.put(x, y, c);
                }
            }
            return;
        }
        let (cx, cy) = (p[0].round() as i64, p[1].round() as i64);
        let r = 0.5 * width_px;
        let ri = r.ceil() as i64;
        for dy in -ri..=ri {
            for dx in -ri..=ri {
                let (x, y) = (cx + dx, cy + dy);
                if ((x as f64 - p[0]).powi(2) + (y as f64 - p[1]).powi(2)).sqrt() <= r
                    || (dx == 0 && dy == 0)
                {
                    self.put(x, y, c);
                }
            }
        }
    }

    /// A line segment; `phase_px` is where in the dash pattern it starts, the returned value
    /// where it ends (pass it on to continue a pattern along a polyline).
    pub fn line(&mut self, a: [f64; 2], b: [f64; 2], s: &Stroke, phase_px: f64) -> f64 {
        let len = (b[0] - a[0]).hypot(b[1] - a[1]);
        if !len.is_finite() {
            return phase_px;
        }
        // Far outside any picture: nothing to draw (and no runaway loop).
        if len > 1e5 {
            return phase_px;
        }
        let n = (len * 2.0).ceil().max(1.0) as usize;
        for k in 0..=n {
            let t = k as f64 / n as f64;
            let d = phase_px + t * len;
            let on = match s.dash_px {
                Some((on, off)) if on + off > 0.0 => d.rem_euclid(on + off) < on,
                _ => true,
            };
            if on {
                self.stamp(
                    [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])],
                    s.width_px,
                    s.colour,
                );
            }
        }
        phase_px + len
    }

    /// An open polyline, the dash pattern running on through the vertices.
    pub fn polyline(&mut self, pts: &[[f64; 2]], s: &Stroke) {
        let mut phase = 0.0;
        for w in pts.windows(2) {
            phase = self.line(w[0], w[1], s, phase);
        }
    }

    /// A closed polygon outline; each edge starts its dash pattern afresh, so the corners are
    /// always drawn.
    pub fn polygon(&mut self, pts: &[[f64; 2]], s: &Stroke) {
        for k in 0..pts.len() {
            self.line(pts[k], pts[(k + 1) % pts.len()], s, 0.0);
        }
    }

    /// Fills a polygon (any simple polygon, even-odd rule) with `c` at opacity `alpha`.
    pub fn fill_polygon(&mut self, pts: &[[f64; 2]], c: [u8; 3], alpha: f64) {
        if pts.len() < 3 || pts.iter().flatten().any(|v| !v.is_finite()) {
            return;
        }
        let h = i64::from(self.img.height());
        let w = i64::from(self.img.width());
        let y_lo = pts.iter().map(|p| p[1]).fold(f64::INFINITY, f64::min);
        let y_hi = pts.iter().map(|p| p[1]).fold(f64::NEG_INFINITY, f64::max);
        let y0 = (y_lo.ceil() as i64).max(0);
        let y1 = (y_hi.floor() as i64).min(h - 1);
        let mut xs = Vec::new();
        for y in y0..=y1 {
            let yc = y as f64;
            xs.clear();
            for k in 0..pts.len() {
                let (p, q) = (pts[k], pts[(k + 1) % pts.len()]);
                if (p[1] <= yc && q[1] > yc) || (q[1] <= yc && p[1] > yc) {
                    xs.push(p[0] + (yc - p[1]) / (q[1] - p[1]) * (q[0] - p[0]));
                }
            }
            xs.sort_by(f64::total_cmp);
            for pair in xs.chunks(2) {
                if let [a, b] = pair {
                    let xa = (a.ceil() as i64).max(0);
                    let xb = (b.floor() as i64).min(w - 1);
                    for x in xa..=xb {
                        self.blend(x, y, c, alpha);
                    }
                }
            }
        }
    }

    /// Fills a pixel rectangle (clipped).
    pub fn fill_rect(&mut self, r: PxRect, c: [u8; 3]) {
        for y in r.y0..=r.y1 {
            for x in r.x0..=r.x1 {
                self.put(x, y, c);
            }
        }
    }

    /// A filled dot of diameter `size_px` at `p`.
    pub fn dot(&mut self, p: [f64; 2], size_px: f64, c: [u8; 3]) {
        self.stamp(p, size_px, c);
    }

    /// A plus-shaped marker of half-size `r_px`.
    pub fn cross(&mut self, p: [f64; 2], r_px: f64, s: &Stroke) {
        self.line([p[0] - r_px, p[1]], [p[0] + r_px, p[1]], s, 0.0);
        self.line([p[0], p[1] - r_px], [p[0], p[1] + r_px], s, 0.0);
    }

    /// Writes `text` with its top-left corner at `at`, glyphs `scale` pixels per font cell;
    /// returns the width drawn, pixels. Lower-case letters are drawn as capitals; a character
    /// the font lacks is drawn as `?`. Not clipped by the clip rectangle.
    pub fn text(&mut self, text: &str, at: [i64; 2], scale: i64, c: [u8; 3]) -> i64 {
        let clip = self.clip.take();
        for (k, ch) in text.chars().enumerate() {
            let g = glyph(ch);
            let x0 = at[0] + k as i64 * GLYPH_ADVANCE * scale;
            for (row, bits) in g.iter().enumerate() {
                for col in 0..5 {
                    if bits & (0x10 >> col) != 0 {
                        for dy in 0..scale {
                            for dx in 0..scale {
                                self.put(x0 + col * scale + dx, at[1] + row as i64 * scale + dy, c);
                            }
                        }
                    }
                }
            }
        }
        self.clip = clip;
        text_width(text, scale)
    }

    /// The same, turned a quarter turn counter-clockwise (reading bottom to top), with the
    /// top-left corner of its bounding box at `at`.
    pub fn text_up(&mut self, text: &str, at: [i64; 2], scale: i64, c: [u8; 3]) {
        let clip = self.clip.take();
        let w = text_width(text, scale);
        for (k, ch) in text.chars().enumerate() {
            let g = glyph(ch);
            for (row, bits) in g.iter().enumerate() {
                for col in 0..5 {
                    if bits & (0x10 >> col) != 0 {
                        for dy in 0..scale {
                            for dx in 0..scale {
                                // Unrotated (x, y) in the text box -> (y, w - 1 - x).
                                let x = (k as i64 * GLYPH_ADVANCE + col) * scale + dx;
                                let y = row as i64 * scale + dy;
                                self.put(at[0] + y, at[1] + w - 1 - x, c);
                            }
                        }
                    }
                }
            }
        }
        self.clip = clip;
    }
}

/// Font cells from one glyph's left edge to the next one's.
pub const GLYPH_ADVANCE: i64 = 6;
/// Font cells of a glyph's height.
pub const GLYPH_HEIGHT: i64 = 7;

/// Width of `text` in pixels at `scale` (no trailing gap).
#[must_use]
pub fn text_width(text: &str, scale: i64) -> i64 {
    let n = text.chars().count() as i64;
    if n == 0 {
        0
    } else {
        (n * GLYPH_ADVANCE - 1) * scale
    }
}

/// 5 x 7 glyphs, one row per byte, bit 4 the leftmost column.
fn glyph(ch: char) -> [u8; 7] {
    match ch.to_ascii_uppercase() {
        '0' => [0x0E, 0x11, 0x13, 0x15, 0x19, 0x11, 0x0E],
        '1' => [0x04, 0x0C, 0x04, 0x04, 0x04, 0x04, 0x0E],
        '2' => [0x0E, 0x11, 0x01, 0x02, 0x04, 0x08, 0x1F],
        '3' => [0x1F, 0x02, 0x04, 0x02, 0x01, 0x11, 0x0E],
        '4' => [0x02, 0x06, 0x0A, 0x12, 0x1F, 0x02, 0x02],
        '5' => [0x1F, 0x10, 0x1E, 0x01, 0x01, 0x11, 0x0E],
        '6' => [0x06, 0x08, 0x10, 0x1E, 0x11, 0x11, 0x0E],
        '7' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x08, 0x08],
        '8' => [0x0E, 0x11, 0x11, 0x0E, 0x11, 0x11, 0x0E],
        '9' => [0x0E, 0x11, 0x11, 0x0F, 0x01, 0x02, 0x0C],
        'A' => [0x0E, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11],
        'B' => [0x1E, 0x11, 0x11, 0x1E, 0x11, 0x11, 0x1E],
        'C' => [0x0E, 0x11, 0x10, 0x10, 0x10, 0x11, 0x0E],
        'D' => [0x1C, 0x12, 0x11, 0x11, 0x11, 0x12, 0x1C],
        'E' => [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x1F],
        'F' => [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x10],
        'G' => [0x0E, 0x11, 0x10, 0x17, 0x11, 0x11, 0x0F],
        'H' => [0x11, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11],
        'I' => [0x0E, 0x04, 0x04, 0x04, 0x04, 0x04, 0x0E],
        'J' => [0x07, 0x02, 0x02, 0x02, 0x02, 0x12, 0x0C],
        'K' => [0x11, 0x12, 0x14, 0x18, 0x14, 0x12, 0x11],
        'L' => [0x10, 0x10, 0x10, 0x10, 0x10, 0x10, 0x1F],
        'M' => [0x11, 0x1B, 0x15, 0x15, 0x11, 0x11, 0x11],
        'N' => [0x11, 0x11, 0x19, 0x15, 0x13, 0x11, 0x11],
        'O' => [0x0E, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E],
        'P' => [0x1E, 0x11, 0x11, 0x1E, 0x10, 0x10, 0x10],
        'Q' => [0x0E, 0x11, 0x11, 0x11, 0x15, 0x12, 0x0D],
        'R' => [0x1E, 0x11, 0x11, 0x1E, 0x14, 0x12, 0x11],
        'S' => [0x0F, 0x10, 0x10, 0x0E, 0x01, 0x01, 0x1E],
        'T' => [0x1F, 0x04, 0x04, 0x04, 0x04, 0x04, 0x04],
        'U' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E],
        'V' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x0A, 0x04],
        'W' => [0x11, 0x11, 0x11, 0x15, 0x15, 0x15, 0x0A],
        'X' => [0x11, 0x11, 0x0A, 0x04, 0x0A, 0x11, 0x11],
        'Y' => [0x11, 0x11, 0x11, 0x0A, 0x04, 0x04, 0x04],
        'Z' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x10, 0x1F],
        ' ' => [0; 7],
        '.' => [0x00, 0x00, 0x00, 0x00, 0x00, 0x0C, 0x0C],
        ',' => [0x00, 0x00, 0x00, 0x00, 0x0C, 0x04, 0x08],
        '-' => [0x00, 0x00, 0x00, 0x1F, 0x00, 0x00, 0x00],
        '+' => [0x00, 0x04, 0x04, 0x1F, 0x04, 0x04, 0x00],
        ':' => [0x00, 0x0C, 0x0C, 0x00, 0x0C, 0x0C, 0x00],
        '(' => [0x02, 0x04, 0x08, 0x08, 0x08, 0x04, 0x02],
        ')' => [0x08, 0x04, 0x02, 0x02, 0x02, 0x04, 0x08],
        '[' => [0x0E, 0x08, 0x08, 0x08, 0x08, 0x08, 0x0E],
        ']' => [0x0E, 0x02, 0x02, 0x02, 0x02, 0x02, 0x0E],
        '/' => [0x00, 0x01, 0x02, 0x04, 0x08, 0x10, 0x00],
        '=' => [0x00, 0x00, 0x1F, 0x00, 0x1F, 0x00, 0x00],
        '%' => [0x18, 0x19, 0x02, 0x04, 0x08, 0x13, 0x03],
        '_' => [0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x1F],
        '#' => [0x0A, 0x0A, 0x1F, 0x0A, 0x1F, 0x0A, 0x0A],
        '*' => [0x00, 0x04, 0x15, 0x0E, 0x15, 0x04, 0x00],
        '<' => [0x02, 0x04, 0x08, 0x10, 0x08, 0x04, 0x02],
        '>' => [0x08, 0x04, 0x02, 0x01, 0x02, 0x04, 0x08],
        '\'' => [0x04, 0x04, 0x08, 0x00, 0x00, 0x00, 0x00],
        // Plus-minus and the degree sign, the two non-ASCII symbols plots need.
        '\u{b1}' => [0x04, 0x04, 0x1F, 0x04, 0x04, 0x00, 0x1F],
        '\u{b0}' => [0x0C, 0x12, 0x12, 0x0C, 0x00, 0x00, 0x00],
        _ => [0x0E, 0x11, 0x01, 0x02, 0x04, 0x00, 0x04],
    }
}

/// About `max_ticks` round tick values (1, 2 or 5 times a power of ten apart) covering
/// `[lo, hi]`, and their spacing. Empty for a non-finite or empty interval.
#[must_use]
pub fn nice_ticks(lo: f64, hi: f64, max_ticks: usize) -> (Vec<f64>, f64) {
    if !(lo.is_finite() && hi.is_finite()) || hi <= lo || max_ticks < 2 {
        return (Vec::new(), 0.0);
    }
    let raw = (hi - lo) / (max_ticks - 1) as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag);
    // A bound that is a tick up to rounding (0.7 / 0.1 = 6.999...) is one.
    let first = (lo / step - 1e-9).ceil() as i64;
    let last = (hi / step + 1e-9).floor() as i64;
    let ticks = (first..=last).map(|k| k as f64 * step).collect();
    (ticks, step)
}

/// A tick label for `v` on ticks `step` apart: as many decimals as the step needs.
#[must_use]
pub fn tick_label(v: f64, step: f64) -> String {
    let decimals = if step > 0.0 && step < 1.0 {
        (-step.log10()).ceil().max(0.0) as usize
    } else {
        0
    };
    // No "-0.00".
    let v = if v.abs() < 0.5 * step { 0.0 } else { v };
    format!("{v:.decimals$}")
}

/// A data-to-pixel mapping for a rectangle of the canvas.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Axes {
    /// The plot area on the canvas.
    pub area: PxRect,
    /// Data x at the area's left and right edges.
    pub x: [f64; 2],
    /// Data y at the area's bottom and top edges (y grows upwards).
    pub y: [f64; 2],
}

impl Axes {
    /// Axes mapping `x` and `y` onto `area`.
    #[must_use]
    pub fn new(area: PxRect, x: [f64; 2], y: [f64; 2]) -> Self {
        Self { area, x, y }
    }

    /// Axes with equal scales on x and y (a top view): the data rectangle `x` x `y` centred in
    /// `area`, as large as fits; the ranges grow along the axis with room to spare.
    #[must_use]
    pub fn equal(area: PxRect, x: [f64; 2], y: [f64; 2]) -> Self {
        let (w, h) = (area.width() as f64, area.height() as f64);
        let (dx, dy) = ((x[1] - x[0]).max(1e-9), (y[1] - y[0]).max(1e-9));
        let scale = (w / dx).min(h / dy);
        let (cx, cy) = (0.5 * (x[0] + x[1]), 0.5 * (y[0] + y[1]));
        let (hx, hy) = (0.5 * w / scale, 0.5 * h / scale);
        Self {
            area,
            x: [cx - hx, cx + hx],
            y: [cy - hy, cy + hy],
        }
    }

    /// The pixel position of data point `p`.
    #[must_use]
    pub fn to_px(&self, p: [f64; 2]) -> [f64; 2] {
        let a = &self.area;
        [
            a.x0 as f64 + (p[0] - self.x[0]) / (self.x[1] - self.x[0]) * a.width() as f64,
            a.y1 as f64 - (p[1] - self.y[0]) / (self.y[1] - self.y[0]) * a.height() as f64,
        ]
    }

    /// Pixels per data unit along x.
    #[must_use]
    pub fn px_per_x(&self) -> f64 {
        self.area.width() as f64 / (self.x[1] - self.x[0])
    }

    /// Draws a light grid, the frame, tick marks with labels (about `x_ticks` and `y_ticks`
    /// of them), the x label centred below and the y label turned up on the left.
    pub fn draw(
        &self,
        c: &mut Canvas,
        x_ticks: usize,
        y_ticks: usize,
        x_label: &str,
        y_label: &str,
    ) {
        let a = self.area;
        let grid = Stroke::solid(GRID, 1.0);
        let ink = Stroke::solid(INK, 1.0);
        let (xt, xs) = nice_ticks(self.x[0], self.x[1], x_ticks);
        let (yt, ys) = nice_ticks(self.y[0], self.y[1], y_ticks);
        c.set_clip(Some(a));
        for &v in &xt {
            let px = self.to_px([v, self.y[0]])[0];
            c.line([px, a.y0 as f64], [px, a.y1 as f64], &grid, 0.0);
        }
        for &v in &yt {
            let py = self.to_px([self.x[0], v])[1];
            c.line([a.x0 as f64, py], [a.x1 as f64, py], &grid, 0.0);
        }
        c.set_clip(None);
        let corners = [
            [a.x0 as f64, a.y0 as f64],
            [a.x1 as f64, a.y0 as f64],
            [a.x1 as f64, a.y1 as f64],
            [a.x0 as f64, a.y1 as f64],
        ];
        c.polygon(&corners, &ink);
        let scale = 2;
        let mut max_label_w = 0;
        for &v in &xt {
            let px = self.to_px([v, self.y[0]])[0];
            c.line([px, a.y1 as f64], [px, a.y1 as f64 + 6.0], &ink, 0.0);
            let s = tick_label(v, xs);
            let w = text_width(&s, scale);
            c.text(&s, [px.round() as i64 - w / 2, a.y1 + 10], scale, INK);
        }
        for &v in &yt {
            let py = self.to_px([self.x[0], v])[1];
            c.line([a.x0 as f64 - 6.0, py], [a.x0 as f64, py], &ink, 0.0);
            let s = tick_label(v, ys);
            let w = text_width(&s, scale);
            max_label_w = max_label_w.max(w);
            c.text(&s, [a.x0 - 10 - w, py.round() as i64 - 7], scale, INK);
        }
        let w = text_width(x_label, scale);
        c.text(x_label, [(a.x0 + a.x1) / 2 - w / 2, a.y1 + 34], scale, INK);
        let h = text_width(y_label, scale);
        c.text_up(
            y_label,
            [a.x0 - 34 - max_label_w, (a.y0 + a.y1) / 2 - h / 2],
            scale,
            INK,
        );
    }
}

/// One legend entry: a line sample (or a dot) and its label.
#[derive(Debug, Clone, PartialEq)]
pub struct LegendEntry {
    /// How the sample is drawn.
    pub stroke: Stroke,
    /// Draw a dot on the sample too.
    pub dot: bool,
    /// The label.
    pub label: String,
}

/// Draws a framed legend with its top-left corner at `at`; returns its pixel rectangle.
pub fn legend(c: &mut Canvas, at: [i64; 2], entries: &[LegendEntry]) -> PxRect {
    let scale = 2;
    let row_h = 24;
    let sample_w = 40;
    let text_w = entries
        .iter()
        .map(|e| text_width(&e.label, scale))
        .max()
        .unwrap_or(0);
    let r = PxRect {
        x0: at[0],
        y0: at[1],
        x1: at[0] + 12 + sample_w + 14 + text_w + 12,
        y1: at[1] + 8 + row_h * entries.len() as i64 + 4,
    };
    c.fill_rect(r, WHITE);
    c.polygon(
        &[
            [r.x0 as f64, r.y0 as f64],
            [r.x1 as f64, r.y0 as f64],
            [r.x1 as f64, r.y1 as f64],
            [r.x0 as f64, r.y1 as f64],
        ],
        &Stroke::solid(INK, 1.0),
    );
    for (k, e) in entries.iter().enumerate() {
        let y = (r.y0 + 8 + row_h * k as i64 + 7) as f64;
        let x0 = (r.x0 + 12) as f64;
        c.line([x0, y], [x0 + sample_w as f64, y], &e.stroke, 0.0);
        if e.dot {
            c.dot([x0 + 0.5 * sample_w as f64, y], 7.0, e.stroke.colour);
        }
        c.text(
            &e.label,
            [r.x0 + 12 + sample_w + 14, y as i64 - 7],
            scale,
            INK,
        );
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round_and_cover() {
        let (t, s) = nice_ticks(0.2, 0.7, 6);
        assert_eq!(s, 0.1);
        assert_eq!(t.len(), 6);
        assert!((t[0] - 0.2).abs() < 1e-12 && (t[5] - 0.7).abs() < 1e-12);
        assert_eq!(tick_label(t[1], s), "0.3");
        assert_eq!(tick_label(-1e-17, 0.05), "0.00");
        assert!(nice_ticks(1.0, 1.0, 5).0.is_empty());
        assert!(nice_ticks(f64::NAN, 1.0, 5).0.is_empty());
    }

    #[test]
    fn equal_axes_keep_the_aspect() {
        let a = Axes::equal(
            PxRect {
                x0: 0,
                y0: 0,
                x1: 400,
                y1: 200,
            },
            [0.0, 1.0],
            [0.0, 1.0],
        );
        let p = a.to_px([1.0, 1.0]);
        let q = a.to_px([0.0, 0.0]);
        assert!(((p[0] - q[0]) - (q[1] - p[1])).abs() < 1e-9);
        assert_eq!(a.to_px([0.5, 0.5]), [200.0, 100.0]);
    }

    #[test]
    fn dashed_polygons_ink_their_corners() {
        let mut c = Canvas::new(50, 50, WHITE);
        let s = Stroke::dashed([255, 0, 0], 2.0, 3.0, 5.0);
        c.polygon(&[[5.0, 5.0], [40.0, 5.0], [40.0, 30.0], [5.0, 30.0]], &s);
        for p in [(5, 5), (40, 5), (40, 30), (5, 30)] {
            assert_eq!(c.image().get_pixel(p.0, p.1).0, [255, 0, 0]);
        }
        // Gaps exist.
        let inked = (5..=40)
            .filter(|&x| c.image().get_pixel(x, 5).0 == [255, 0, 0])
            .count();
        assert!(inked > 10 && inked < 30, "{inked}");
    }
}
