//! Boxes in 3D (issue item 7): a top face 4-6 cm above the table is misplaced by a map of the
//! table plane by `h / H` times its distance from the optical axis, and looks larger by
//! `H / (H - h)`. With a full projective camera ([`crate::calib::Projective`]) each detection is
//! fitted as a box standing on the table: footprint pose, length, width and height, so that
//! its projected top edges and the outer edges of its visible side faces fall on the edge points
//! identification measured.
//!
//! Where no side face shows (a box right under the camera), the height is not observable from one
//! image: a weak prior (default 5 cm, sigma 2 cm) then settles it, and the result says
//! `height_observed: false`.

use serde::Serialize;
use slp_hal::math::wrap_angle;
use slp_hal::{BoxFootprint, PlanarPose};

use crate::calib::Projective;
use crate::identify::{Detection, ImageRect, wrap_half_pi};

/// Settings of the 3D fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitConfig {
    /// Prior mean of a box's height, metres. Default 0.05.
    pub height_prior_m: f64,
    /// Prior standard deviation, metres. Default 0.02.
    pub height_prior_sigma_m: f64,
    /// Standard deviation of a measured edge point, pixels (weighs the prior). Default 0.3.
    pub edge_sigma_px: f64,
}

impl Default for FitConfig {
    fn default() -> Self {
        Self {
            height_prior_m: 0.05,
            height_prior_sigma_m: 0.02,
            edge_sigma_px: 0.3,
        }
    }
}

/// A box fitted in 3D.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Box3 {
    /// The footprint on the table (world frame, z = 0): `pose.theta_rad`, the length axis, in
    /// `(-pi/2, pi/2]`, and `length_m >= width_m`.
    pub footprint: BoxFootprint,
    /// Height, metres.
    pub height_m: f64,
    /// Whether a side face constrained the height (else the prior did).
    pub height_observed: bool,
    /// RMS distance of the edge points from the fitted box's edges, pixels.
    pub rms_px: f64,
}

/// Top (z = h) or bottom (z = 0) edge of face `k` (body normal at angle `k pi / 2`), world.
fn face_edge(p: &[f64; 6], k: usize, top: bool) -> [[f64; 3]; 2] {
    let [x, y, th, l, b, h] = *p;
    let a = th + k as f64 * std::f64::consts::FRAC_PI_2;
    let (n, t) = ([a.cos(), a.sin()], [-a.sin(), a.cos()]);
    let (hn, ht) = if k.is_multiple_of(2) {
        (l / 2.0, b / 2.0)
    } else {
        (b / 2.0, l / 2.0)
    };
    let z = if top { h } else { 0.0 };
    let e = |s: f64| {
        [
            x + hn * n[0] + s * ht * t[0],
            y + hn * n[1] + s * ht * t[1],
            z,
        ]
    };
    [e(-1.0), e(1.0)]
}

/// Signed distance of `q` from the image line through the projections of `seg`.
fn line_dist(cam: &Projective, seg: &[[f64; 3]; 2], q: [f64; 2]) -> Option<f64> {
    let a = cam.project(seg[0])?;
    let b = cam.project(seg[1])?;
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let n = dx.hypot(dy);
    (n > 1e-9).then(|| ((q[0] - a[0]) * dy - (q[1] - a[1]) * dx) / n)
}

/// Fits `det` as a box on the table seen by `cam`. `None` when the detection has no measured
/// sides or the fit does not converge to a sensible box.
#[must_use]
pub fn fit_box(det: &Detection, cam: &Projective, cfg: &FitConfig) -> Option<Box3> {
    let h0 = cfg.height_prior_m;
    let init = init_from_rect(&det.rect, cam, h0)?;
    // Face of each measured side: the body face whose world normal is nearest the side's.
    let mut obs: Vec<(usize, bool, [f64; 2])> = Vec::new();
    let mut observed = false;
    for side in &det.sides {
        if side.top_px.len() < 3 {
            continue;
        }
        let n = side.top_px.len() as f64;
        let m = side
            .top_px
            .iter()
            .fold([0.0, 0.0], |a, p| [a[0] + p[0] / n, a[1] + p[1] / n]);
        let q = [m[0] + 5.0 * side.normal[0], m[1] + 5.0 * side.normal[1]];
        let (Some(wa), Some(wb)) = (cam.back_project(m, h0), cam.back_project(q, h0)) else {
            continue;
        };
        let ang = (wb[1] - wa[1]).atan2(wb[0] - wa[0]);
        let k = (0..4)
            .min_by(|&i, &j| {
                let di = wrap_angle(ang - init[2] - i as f64 * std::f64::consts::FRAC_PI_2).abs();
                let dj = wrap_angle(ang - init[2] - j as f64 * std::f64::consts::FRAC_PI_2).abs();
                di.total_cmp(&dj)
            })
            .unwrap_or(0);
        obs.extend(side.top_px.iter().map(|&p| (k, true, p)));
        // Only a face turned towards the camera can show; anything else is the edge's blur.
        let faces_camera = cam.center().is_some_and(|c| {
            let a = init[2] + k as f64 * std::f64::consts::FRAC_PI_2;
            let half = if k.is_multiple_of(2) {
                init[3]
            } else {
                init[4]
            } / 2.0;
            let (fx, fy) = (init[0] + half * a.cos(), init[1] + half * a.sin());
            (c[0] - fx) * a.cos() + (c[1] - fy) * a.sin() > 0.0
        });
        if faces_camera && !side.bottom_px.is_empty() {
            observed = true;
            obs.extend(side.bottom_px.iter().map(|&p| (k, false, p)));
        }
    }
    if obs.len() < 8 {
        return None;
    }
    let prior_w = cfg.edge_sigma_px / cfg.height_prior_sigma_m.max(1e-6);
    let residuals = |p: &[f64; 6]| -> Option<Vec<f64>> {
        let mut r = Vec::with_capacity(obs.len() + 1);
        for &(k, top, q) in &obs {
            r.push(line_dist(cam, &face_edge(p, k, top), q)?);
        }
        r.push(prior_w * (p[5] - h0));
        Some(r)
    };
    let mut p = init;
    let mut r = residuals(&p)?;
    let sq = |r: &[f64]| r.iter().map(|v| v * v).sum::<f64>();
    let mut lambda = 1e-3;
    for _ in 0..40 {
        let steps = [1e-6, 1e-6, 1e-6, 1e-6, 1e-6, 1e-6];
        let mut jac = vec![[0.0; 6]; r.len()];
        for k in 0..6 {
            let mut pk = p;
            pk[k] += steps[k];
            let rk = residuals(&pk)?;
            for (i, row) in jac.iter_mut().enumerate() {
                row[k] = (rk[i] - r[i]) / steps[k];
            }
        }
        let mut jtj = nalgebra::Matrix6::<f64>::zeros();
        let mut jtr = nalgebra::Vector6::<f64>::zeros();
        for (row, ri) in jac.iter().zip(&r) {
            let j = nalgebra::Vector6::from_row_slice(row);
            jtj += j * j.transpose();
            jtr += j * *ri;
        }
        let mut improved = false;
        for _ in 0..10 {
            let mut a = jtj;
            for i in 0..6 {
                a[(i, i)] += lambda * (jtj[(i, i)] + 1e-9);
            }
            let Some(step) = a.lu().solve(&(-jtr)) else {
                lambda *= 10.0;
                continue;
            };
            let mut cand = p;
            for i in 0..6 {
                cand[i] += step[i];
            }
            if let Some(rc) = residuals(&cand)
                && sq(&rc) < sq(&r)
            {
                let gain = sq(&r) - sq(&rc);
                p = cand;
                r = rc;
                lambda = (lambda * 0.3).max(1e-12);
                improved = gain > 1e-12;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    let [x, y, mut th, mut l, mut b, h] = p;
    if !(l > 0.0 && b > 0.0 && h > 0.0 && p.iter().all(|v| v.is_finite())) {
        return None;
    }
    if b > l {
        std::mem::swap(&mut l, &mut b);
        th += std::f64::consts::FRAC_PI_2;
    }
    let n = (r.len() - 1).max(1) as f64;
    Some(Box3 {
        footprint: BoxFootprint::new(PlanarPose::new(x, y, wrap_half_pi(th)), l, b),
        height_m: h,
        height_observed: observed,
        rms_px: (sq(&r[..r.len() - 1]) / n).sqrt(),
    })
}

/// `[x, y, theta, l, b, h0]` from the image rectangle back-projected onto `z = h0`.
fn init_from_rect(rect: &ImageRect, cam: &Projective, h0: f64) -> Option<[f64; 6]> {
    let c = rect.corners();
    let mut w = [[0.0; 2]; 4];
    for (k, p) in c.iter().enumerate() {
        w[k] = cam.back_project(*p, h0)?;
    }
    let d = |p: [f64; 2], q: [f64; 2]| (p[0] - q[0]).hypot(p[1] - q[1]);
    let cx = w.iter().map(|p| p[0]).sum::<f64>() / 4.0;
    let cy = w.iter().map(|p| p[1]).sum::<f64>() / 4.0;
    // Corners 1 -> 0 and 2 -> 3 run along the length axis.
    let v = [
        w[0][0] - w[1][0] + w[3][0] - w[2][0],
        w[0][1] - w[1][1] + w[3][1] - w[2][1],
    ];
    let l = (d(w[0], w[1]) + d(w[3], w[2])) / 2.0;
    let b = (d(w[0], w[3]) + d(w[1], w[2])) / 2.0;
    Some([cx, cy, v[1].atan2(v[0]), l, b, h0])
}
