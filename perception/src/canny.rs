//! Canny's edge detector on a window of an image, computing exactly what imageproc 0.27's
//! `edges::canny` computes on that window cropped out: the same Gaussian kernel (sigma 1.4,
//! radius 3) applied row then column with each pass truncated to `u8`, the 3 x 3 Sobel
//! gradients, their `f32` magnitude, non-maximum suppression along the gradient direction
//! quantised to 45 degrees, and hysteresis over the same six neighbours. Borders repeat the
//! window's edge pixels, as imageproc's filters do.
//!
//! What differs is the cost: the buffers are kept between calls, rows whose blur is zero are
//! skipped, and the direction (an `atan2`) is computed only where the gradient is not zero. On
//! the threshold mask (0 or 255) that is a thin band around each blob.

use image::GrayImage;

/// imageproc's Canny blur.
const SIGMA: f32 = 1.4;

/// Buffers of [`Canny::run`], kept between calls.
#[derive(Debug, Clone, Default)]
pub(crate) struct Canny {
    kernel: Vec<f32>,
    horiz: Vec<u8>,
    blur: Vec<u8>,
    /// Per row of `horiz`: any pixel not zero.
    row_set: Vec<bool>,
    acc: Vec<f32>,
    gx: Vec<i16>,
    gy: Vec<i16>,
    mag: Vec<f32>,
    thin: Vec<f32>,
    stack: Vec<(usize, usize)>,
}

/// imageproc's `gaussian_kernel_f32(SIGMA)`.
fn gaussian_kernel() -> Vec<f32> {
    let pdf = |x: f32| {
        (SIGMA * (2.0 * std::f32::consts::PI).sqrt()).recip()
            * (-x.powi(2) / (2.0 * SIGMA.powi(2))).exp()
    };
    let r = (2.0 * SIGMA).ceil() as usize;
    let mut k = vec![0.0f32; 2 * r + 1];
    for i in 0..=r {
        let v = pdf(i as f32);
        k[r + i] = v;
        k[r - i] = v;
    }
    let sum: f32 = k.iter().sum();
    k.iter_mut().for_each(|x| *x /= sum);
    k
}

/// imageproc's clamp of an `f32` to `u8`: truncation inside `(0, 255)`.
fn clamp_u8(x: f32) -> u8 {
    if x < 255.0 {
        if x > 0.0 { x as u8 } else { 0 }
    } else {
        255
    }
}

/// The gradient direction quantised to 45 degrees (imageproc's 0, 45, 90 and 135).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Direction {
    Horizontal,
    Rising,
    Vertical,
    Falling,
}

/// imageproc's quantisation: `atan2(gy, gx)` in degrees, folded into `[0, 180)`, against 22.5,
/// 67.5, 112.5 and 157.5.
fn direction_by_atan(gx: i16, gy: i16) -> Direction {
    const RADIANS_TO_DEGREES: f32 = 180f32 / std::f32::consts::PI;
    let mut angle = f32::from(gy).atan2(f32::from(gx)) * RADIANS_TO_DEGREES;
    if angle < 0.0 {
        angle += 180.0;
    }
    if !(22.5..157.5).contains(&angle) {
        Direction::Horizontal
    } else if (22.5..67.5).contains(&angle) {
        Direction::Rising
    } else if (67.5..112.5).contains(&angle) {
        Direction::Vertical
    } else {
        Direction::Falling
    }
}

/// [`direction_by_atan`] without the `atan2`: the slope `|gy / gx|` against tan 22.5 and
/// tan 67.5 degrees. Slopes within a relative 1e-5 of either (where the `f32` rounding of the
/// angle could fall on the other side) take the `atan2`.
fn direction(gx: i16, gy: i16) -> Direction {
    const TAN_22_5: f64 = 0.414_213_562_373_095_03;
    const TAN_67_5: f64 = 2.414_213_562_373_095;
    let (gx0, gy0) = (gx, gy);
    // The gradient and its opposite have the same direction: fold onto gy >= 0 (the `atan2`
    // below takes the gradient unfolded: imageproc's folding by adding 180 degrees rounds).
    let (gx, gy) = if gy < 0 {
        (-i32::from(gx), -i32::from(gy))
    } else {
        (i32::from(gx), i32::from(gy))
    };
    if gx == 0 {
        return if gy == 0 {
            Direction::Horizontal
        } else {
            Direction::Vertical
        };
    }
    // The slope gy / |gx| against t, as gy against t |gx| (no division).
    let (fy, fx) = (f64::from(gy), f64::from(gx.abs()));
    let near = |t: f64| (fy - t * fx).abs() <= 1e-5 * t * fx;
    if near(TAN_22_5) || near(TAN_67_5) {
        return direction_by_atan(gx0, gy0);
    }
    if fy < TAN_22_5 * fx {
        Direction::Horizontal
    } else if fy > TAN_67_5 * fx {
        Direction::Vertical
    } else if gx > 0 {
        Direction::Rising
    } else {
        Direction::Falling
    }
}

/// imageproc's magnitude `hypot(gx, gy)` in `f32`, as the square root of the sum of squares:
/// for gradients of a `u8` image (`|gx|, |gy| <= 4 * 255`) the sum is an integer below 2^24,
/// exact in `f32`, and its rounded square root is the rounded `hypot` (tested on every such
/// gradient). Without the library call the row's loop is vectorised.
fn magnitude(gx: i16, gy: i16) -> f32 {
    let (x, y) = (f32::from(gx), f32::from(gy));
    (x * x + y * y).sqrt()
}

impl Canny {
    /// The edges (255, else 0) of the window `[x0, x0 + w) x [y0, y0 + h)` of `img` into
    /// `edges` (resized to `w x h`), as `imageproc::edges::canny` gives for that window cropped
    /// out. Needs `low > 0` (imageproc indexes outside the image for `low == 0`) and a window
    /// inside `img`; the caller checks both.
    pub(crate) fn run(
        &mut self,
        img: &GrayImage,
        [x0, y0, w, h]: [usize; 4],
        low: f32,
        high: f32,
        edges: &mut GrayImage,
    ) {
        if self.kernel.is_empty() {
            self.kernel = gaussian_kernel();
        }
        let n = w * h;
        self.blur_window(img, [x0, y0, w, h]);
        self.gradients(w, h);
        self.suppress(w, h);
        let mut out = std::mem::take(edges).into_raw();
        out.clear();
        out.resize(n, 0);
        self.hysteresis(w, h, low, high, &mut out);
        *edges = GrayImage::from_raw(w as u32, h as u32, out)
            .unwrap_or_else(|| GrayImage::new(w as u32, h as u32));
    }

    /// The blur into `self.blur`: rows, truncated to `u8`, then columns, truncated again.
    fn blur_window(&mut self, img: &GrayImage, [x0, y0, w, h]: [usize; 4]) {
        let k = &self.kernel;
        let r = k.len() / 2;
        let stride = img.width() as usize;
        let raw = img.as_raw();
        self.horiz.clear();
        self.horiz.resize(w * h, 0);
        self.row_set.clear();
        self.row_set.resize(h, false);
        self.acc.clear();
        self.acc.resize(w, 0.0);
        for y in 0..h {
            let row = &raw[(y0 + y) * stride + x0..(y0 + y) * stride + x0 + w];
            let (Some(first), Some(last)) = (
                row.iter().position(|&p| p != 0),
                row.iter().rposition(|&p| p != 0),
            ) else {
                continue;
            };
            self.row_set[y] = true;
            let out = &mut self.horiz[y * w..(y + 1) * w];
            // Zero beyond the kernel's reach of the row's nonzero pixels.
            let lo = first.saturating_sub(r);
            let hi = (last + r).min(w - 1);
            // Where the kernel stays inside the row, tap by tap over all pixels (the compiler
            // vectorises it; each pixel still sums its taps in order); the rest with the clamp.
            let (inner_lo, inner_hi) = (lo.max(r), hi.min(w.saturating_sub(r + 1)));
            if inner_lo <= inner_hi && w > 2 * r {
                let acc = &mut self.acc[..=inner_hi - inner_lo];
                acc.iter_mut().for_each(|a| *a = 0.0);
                for (i, &ki) in k.iter().enumerate() {
                    let src = &row[inner_lo + i - r..=inner_hi + i - r];
                    for (a, &p) in acc.iter_mut().zip(src) {
                        *a += f32::from(p) * ki;
                    }
                }
                for (o, &a) in out[inner_lo..=inner_hi].iter_mut().zip(acc.iter()) {
                    *o = clamp_u8(a);
                }
            }
            for x in (lo..=hi).filter(|&x| !(inner_lo..=inner_hi).contains(&x) || w <= 2 * r) {
                let mut acc = 0.0f32;
                for (i, &ki) in k.iter().enumerate() {
                    let xi = (x + i).saturating_sub(r).min(w - 1);
                    acc += f32::from(row[xi]) * ki;
                }
                out[x] = clamp_u8(acc);
            }
        }
        self.blur.clear();
        self.blur.resize(w * h, 0);
        self.acc.clear();
        self.acc.resize(w, 0.0);
        for y in 0..h {
            let rows = |i: usize| (y + i).saturating_sub(r).min(h - 1);
            if !(0..k.len()).any(|i| self.row_set[rows(i)]) {
                continue;
            }
            self.acc.iter_mut().for_each(|a| *a = 0.0);
            for (i, &ki) in k.iter().enumerate() {
                let src = &self.horiz[rows(i) * w..(rows(i) + 1) * w];
                for (a, &p) in self.acc.iter_mut().zip(src) {
                    *a += f32::from(p) * ki;
                }
            }
            for (o, &a) in self.blur[y * w..(y + 1) * w].iter_mut().zip(&self.acc) {
                *o = clamp_u8(a);
            }
        }
    }

    /// Sobel gradients of `self.blur` and their magnitude.
    fn gradients(&mut self, w: usize, h: usize) {
        let n = w * h;
        for v in [&mut self.gx, &mut self.gy] {
            v.clear();
            v.resize(n, 0);
        }
        self.mag.clear();
        self.mag.resize(n, 0.0);
        let b = &self.blur;
        for y in 0..h {
            let (ym, yp) = (y.saturating_sub(1), (y + 1).min(h - 1));
            let (rm, r0, rp) = (
                &b[ym * w..ym * w + w],
                &b[y * w..y * w + w],
                &b[yp * w..yp * w + w],
            );
            if rm.iter().chain(r0).chain(rp).all(|&p| p == 0) {
                continue;
            }
            let row = y * w..(y + 1) * w;
            let (gxr, gyr) = (&mut self.gx[row.clone()], &mut self.gy[row.clone()]);
            // Inside the row, over equal-length slices the compiler vectorises; the two end
            // pixels with the clamp. |gx|, |gy| <= 4 * 255: i16 holds them.
            if w >= 3 {
                let m = w - 2;
                let (a0, a1, a2) = (&rm[..m], &rm[1..=m], &rm[2..]);
                let (b0, b2) = (&r0[..m], &r0[2..]);
                let (c0, c1, c2) = (&rp[..m], &rp[1..=m], &rp[2..]);
                let (ox, oy) = (&mut gxr[1..=m], &mut gyr[1..=m]);
                for i in 0..m {
                    let p = |r: &[u8]| i16::from(r[i]);
                    ox[i] = (p(a2) - p(a0)) + 2 * (p(b2) - p(b0)) + (p(c2) - p(c0));
                    oy[i] = (p(c0) + 2 * p(c1) + p(c2)) - (p(a0) + 2 * p(a1) + p(a2));
                }
            }
            for x in [0, w - 1] {
                let (xm, xp) = (x.saturating_sub(1), (x + 1).min(w - 1));
                let p = |row: &[u8], x: usize| i16::from(row[x]);
                gxr[x] =
                    (p(rm, xp) - p(rm, xm)) + 2 * (p(r0, xp) - p(r0, xm)) + (p(rp, xp) - p(rp, xm));
                gyr[x] =
                    (p(rp, xm) + 2 * p(rp, x) + p(rp, xp)) - (p(rm, xm) + 2 * p(rm, x) + p(rm, xp));
            }
            for ((m, &gx), &gy) in self.mag[row].iter_mut().zip(gxr.iter()).zip(gyr.iter()) {
                *m = magnitude(gx, gy);
            }
        }
    }

    /// Non-maximum suppression into `self.thin` (zero on the window's border).
    fn suppress(&mut self, w: usize, h: usize) {
        self.thin.clear();
        self.thin.resize(w * h, 0.0);
        let g = &self.mag;
        for y in 1..h.saturating_sub(1) {
            if g[y * w..(y + 1) * w].iter().all(|&m| m == 0.0) {
                continue;
            }
            for x in 1..w - 1 {
                let i = y * w + x;
                let pixel = g[i];
                // A zero magnitude stays zero whichever neighbours are compared.
                if pixel == 0.0 {
                    continue;
                }
                let (c1, c2) = match direction(self.gx[i], self.gy[i]) {
                    Direction::Horizontal => (g[i - 1], g[i + 1]),
                    Direction::Rising => (g[i + w + 1], g[i - w - 1]),
                    Direction::Vertical => (g[i - w], g[i + w]),
                    Direction::Falling => (g[i + w - 1], g[i - w + 1]),
                };
                if !(pixel < c1 || pixel < c2) {
                    self.thin[i] = pixel;
                }
            }
        }
    }

    /// Hysteresis: from each pixel at or above `high` (raster order), the pixels at or above
    /// `low` reached through imageproc's six neighbours.
    fn hysteresis(&mut self, w: usize, h: usize, low: f32, high: f32, out: &mut [u8]) {
        let t = &self.thin;
        self.stack.clear();
        for y in 1..h.saturating_sub(1) {
            for x in 1..w - 1 {
                if !(t[y * w + x] >= high && out[y * w + x] == 0) {
                    continue;
                }
                out[y * w + x] = 255;
                self.stack.push((x, y));
                while let Some((nx, ny)) = self.stack.pop() {
                    for (qx, qy) in [
                        (nx + 1, ny),
                        (nx + 1, ny + 1),
                        (nx, ny + 1),
                        (nx - 1, ny - 1),
                        (nx - 1, ny),
                        (nx - 1, ny + 1),
                    ] {
                        let q = qy * w + qx;
                        if t[q] >= low && out[q] == 0 {
                            out[q] = 255;
                            self.stack.push((qx, qy));
                        }
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use slp_hal::math::SplitMix64;

    fn check(img: &GrayImage, win: [usize; 4], low: f32, high: f32, canny: &mut Canny) {
        let [x0, y0, w, h] = win;
        let crop =
            image::imageops::crop_imm(img, x0 as u32, y0 as u32, w as u32, h as u32).to_image();
        let want = imageproc::edges::canny(&crop, low, high);
        let mut got = GrayImage::default();
        canny.run(img, win, low, high, &mut got);
        assert_eq!(got, want, "window {win:?} low {low} high {high}");
    }

    #[test]
    fn the_direction_without_atan2_is_imageprocs_for_every_gradient() {
        for gx in -1020i16..=1020 {
            for gy in -1020i16..=1020 {
                if gx != 0 || gy != 0 {
                    assert_eq!(
                        direction(gx, gy),
                        direction_by_atan(gx, gy),
                        "gx {gx} gy {gy}"
                    );
                }
            }
        }
    }

    #[test]
    fn the_magnitude_without_hypot_is_imageprocs_for_every_gradient() {
        for gx in -1020i16..=1020 {
            for gy in -1020i16..=1020 {
                let want = f32::from(gx).hypot(f32::from(gy));
                assert_eq!(
                    magnitude(gx, gy).to_bits(),
                    want.to_bits(),
                    "gx {gx} gy {gy}"
                );
            }
        }
    }

    /// Masks of random rotated rectangles (the threshold's look) and grey noise, whole and in
    /// windows, tiny windows included.
    #[test]
    fn edges_match_imageproc_canny() {
        let mut rng = SplitMix64::new(3);
        let mut canny = Canny::default();
        for case in 0..300 {
            let (w, h) = (
                1 + (rng.next_u64() % 90) as u32,
                1 + (rng.next_u64() % 70) as u32,
            );
            let img = if case % 3 == 0 {
                GrayImage::from_fn(w, h, |_, _| image::Luma([(rng.next_u64() % 256) as u8]))
            } else {
                let (cx, cy) = (rng.range(0.0, f64::from(w)), rng.range(0.0, f64::from(h)));
                let (a, b) = (rng.range(1.0, 30.0), rng.range(1.0, 20.0));
                let (s, c) = rng.range(0.0, 3.2).sin_cos();
                GrayImage::from_fn(w, h, |x, y| {
                    let (dx, dy) = (f64::from(x) - cx, f64::from(y) - cy);
                    let inside = (dx * c + dy * s).abs() <= a && (dy * c - dx * s).abs() <= b;
                    image::Luma([if inside { 255 } else { 0 }])
                })
            };
            let (low, high) = if case % 2 == 0 {
                (50.0, 100.0)
            } else {
                let l = rng.range(1.0, 300.0) as f32;
                (l, l + rng.range(0.0, 300.0) as f32)
            };
            let (w, h) = (w as usize, h as usize);
            check(&img, [0, 0, w, h], low, high, &mut canny);
            let x0 = (rng.next_u64() as usize) % w;
            let y0 = (rng.next_u64() as usize) % h;
            let ww = 1 + (rng.next_u64() as usize) % (w - x0);
            let wh = 1 + (rng.next_u64() as usize) % (h - y0);
            check(&img, [x0, y0, ww, wh], low, high, &mut canny);
        }
    }
}
