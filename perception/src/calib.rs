//! Camera calibration against the arm: the paper's affine map (eq. 1), a normalised-DLT
//! homography of the calibration plane, and a full 3x4 projective camera from points at several
//! heights (DLT, then refined by Gauss-Newton on the reprojection error).
//!
//! The inputs are point correspondences only: where the arm's kinematics put the pusher (world)
//! and where its marker shows up in the image ([`find_marker`]).
//!
//! # Frames
//! World: metres, z up, table top z = 0. Image: continuous pixels, pixel `(i, j)` centred at
//! `(i + 0.5, j + 0.5)`.

use image::GrayImage;
use nalgebra::{DMatrix, DVector, Matrix3, Matrix3x4, Vector3, Vector4};
use serde::{Deserialize, Serialize};

use crate::PerceptionError;

/// One calibration point: the pusher (marker) centre in the world and in the image.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Correspondence {
    /// World position, metres.
    pub world_m: [f64; 3],
    /// Image position, pixels.
    pub image_px: [f64; 2],
}

fn check_finite(pts: &[Correspondence]) -> Result<(), PerceptionError> {
    for (index, p) in pts.iter().enumerate() {
        if !p.world_m.iter().all(|v| v.is_finite()) {
            return Err(PerceptionError::NotFinite {
                what: "world",
                index,
            });
        }
        if !p.image_px.iter().all(|v| v.is_finite()) {
            return Err(PerceptionError::NotFinite {
                what: "image",
                index,
            });
        }
    }
    Ok(())
}

/// Similarity normalisation of 2-D points: centroid to the origin, mean distance sqrt(2).
fn normaliser2(pts: impl Iterator<Item = [f64; 2]> + Clone) -> Matrix3<f64> {
    let n = pts.clone().count().max(1) as f64;
    let (sx, sy) = pts
        .clone()
        .fold((0.0, 0.0), |a, p| (a.0 + p[0], a.1 + p[1]));
    let (cx, cy) = (sx / n, sy / n);
    let d = pts.map(|p| (p[0] - cx).hypot(p[1] - cy)).sum::<f64>() / n;
    let s = if d > 1e-12 {
        std::f64::consts::SQRT_2 / d
    } else {
        1.0
    };
    Matrix3::new(s, 0.0, -s * cx, 0.0, s, -s * cy, 0.0, 0.0, 1.0)
}

/// The null vector of `a` (the right singular vector of the smallest singular value), with the
/// ratio of the two smallest singular values (near 1 means degenerate).
fn null_vector(a: DMatrix<f64>) -> (DVector<f64>, f64) {
    let cols = a.ncols();
    // nalgebra's thin SVD drops the null space of a wide matrix: pad with zero rows.
    let a = if a.nrows() < cols {
        let mut p = DMatrix::zeros(cols, cols);
        p.view_mut((0, 0), (a.nrows(), cols)).copy_from(&a);
        p
    } else {
        a
    };
    let svd = a.svd(false, true);
    let Some(v_t) = svd.v_t else {
        return (DVector::zeros(cols), 1.0);
    };
    let s = &svd.singular_values;
    let (mut imin, mut imin2) = (0, 0);
    let mut order: Vec<usize> = (0..s.len()).collect();
    order.sort_by(|&i, &j| s[i].total_cmp(&s[j]));
    if let [a, b, ..] = order.as_slice() {
        imin = *a;
        imin2 = *b;
    }
    let ratio = if s[imin2] > 0.0 {
        s[imin] / s[imin2]
    } else {
        1.0
    };
    (v_t.row(imin).transpose(), ratio)
}

/// The paper's eq. (1): world `[x, y, 1]^T = A [u, v, 1]^T`, solved as `A = X Y^+`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AffineMap {
    /// Rows of `A`.
    pub a: [[f64; 3]; 3],
}

impl AffineMap {
    /// Least-squares fit from `k >= 3` non-collinear points (their z is ignored: the map is of the
    /// plane they lie in).
    ///
    /// # Errors
    /// [`PerceptionError::TooFewPoints`], [`PerceptionError::NotFinite`],
    /// [`PerceptionError::Degenerate`] for collinear image points.
    pub fn fit(pts: &[Correspondence]) -> Result<Self, PerceptionError> {
        check_finite(pts)?;
        if pts.len() < 3 {
            return Err(PerceptionError::TooFewPoints {
                map: "affine",
                needed: 3,
                got: pts.len(),
            });
        }
        // Normalise the image coordinates so Y Y^T is well conditioned, then undo it.
        let t = normaliser2(pts.iter().map(|p| p.image_px));
        let k = pts.len();
        let mut x = DMatrix::zeros(3, k);
        let mut y = DMatrix::zeros(3, k);
        for (j, p) in pts.iter().enumerate() {
            let yn = t * Vector3::new(p.image_px[0], p.image_px[1], 1.0);
            x.set_column(j, &Vector3::new(p.world_m[0], p.world_m[1], 1.0));
            y.set_column(j, &yn);
        }
        let yyt = &y * y.transpose();
        let sv = yyt.singular_values();
        let (smax, smin) = (sv.max(), sv.min());
        if smin.is_nan() || smin <= 1e-9 * smax {
            return Err(PerceptionError::Degenerate {
                map: "affine",
                why: "image points are collinear",
            });
        }
        let Some(inv) = yyt.try_inverse() else {
            return Err(PerceptionError::Degenerate {
                map: "affine",
                why: "Y Y^T is singular",
            });
        };
        // eq. (1): A = X Y^T (Y Y^T)^-1
        let a_n = &x * y.transpose() * inv;
        let a = Matrix3::from_iterator(a_n.iter().copied()) * t;
        Ok(Self {
            a: std::array::from_fn(|r| std::array::from_fn(|c| a[(r, c)])),
        })
    }

    /// World `(x, y)` of an image point.
    #[must_use]
    pub fn image_to_world(&self, uv: [f64; 2]) -> [f64; 2] {
        let a = &self.a;
        [
            a[0][0] * uv[0] + a[0][1] * uv[1] + a[0][2],
            a[1][0] * uv[0] + a[1][1] * uv[1] + a[1][2],
        ]
    }
}

/// A plane homography, world `[x, y, 1]^T ~ H [u, v, 1]^T`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Homography {
    /// Rows of `H` (scaled so `H[2][2] = 1` when possible).
    pub h: [[f64; 3]; 3],
}

impl Homography {
    /// Normalised DLT from `k >= 4` points, no three collinear.
    ///
    /// # Errors
    /// [`PerceptionError::TooFewPoints`], [`PerceptionError::NotFinite`],
    /// [`PerceptionError::Degenerate`].
    pub fn fit(pts: &[Correspondence]) -> Result<Self, PerceptionError> {
        check_finite(pts)?;
        if pts.len() < 4 {
            return Err(PerceptionError::TooFewPoints {
                map: "homography",
                needed: 4,
                got: pts.len(),
            });
        }
        let ti = normaliser2(pts.iter().map(|p| p.image_px));
        let tw = normaliser2(pts.iter().map(|p| [p.world_m[0], p.world_m[1]]));
        let mut a = DMatrix::zeros(2 * pts.len(), 9);
        for (j, p) in pts.iter().enumerate() {
            let s = ti * Vector3::new(p.image_px[0], p.image_px[1], 1.0);
            let d = tw * Vector3::new(p.world_m[0], p.world_m[1], 1.0);
            let (x, y) = (d.x, d.y);
            let r0 = [-s.x, -s.y, -1.0, 0.0, 0.0, 0.0, x * s.x, x * s.y, x];
            let r1 = [0.0, 0.0, 0.0, -s.x, -s.y, -1.0, y * s.x, y * s.y, y];
            for c in 0..9 {
                a[(2 * j, c)] = r0[c];
                a[(2 * j + 1, c)] = r1[c];
            }
        }
        let (v, ratio) = null_vector(a);
        if ratio > 0.5 {
            return Err(PerceptionError::Degenerate {
                map: "homography",
                why: "points do not fix a unique homography (collinear?)",
            });
        }
        let hn = Matrix3::from_row_slice(v.as_slice());
        let Some(tw_inv) = tw.try_inverse() else {
            return Err(PerceptionError::Degenerate {
                map: "homography",
                why: "world points coincide",
            });
        };
        let mut h = tw_inv * hn * ti;
        if h[(2, 2)].abs() > 1e-12 {
            h /= h[(2, 2)];
        }
        Ok(Self {
            h: std::array::from_fn(|r| std::array::from_fn(|c| h[(r, c)])),
        })
    }

    /// World `(x, y)` of an image point.
    #[must_use]
    pub fn image_to_world(&self, uv: [f64; 2]) -> [f64; 2] {
        let h = Matrix3::from_fn(|r, c| self.h[r][c]);
        let p = h * Vector3::new(uv[0], uv[1], 1.0);
        [p.x / p.z, p.y / p.z]
    }
}

/// A full pinhole camera: image `[u, v, 1]^T ~ P [x, y, z, 1]^T`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Projective {
    /// Rows of `P`, scaled to unit Frobenius norm.
    pub p: [[f64; 4]; 3],
}

impl Projective {
    /// Normalised DLT from `k >= 6` points that are not coplanar, refined by Gauss-Newton on the
    /// reprojection error in pixels.
    ///
    /// # Errors
    /// [`PerceptionError::TooFewPoints`], [`PerceptionError::NotFinite`],
    /// [`PerceptionError::Degenerate`] (e.g. every point at one height).
    pub fn fit(pts: &[Correspondence]) -> Result<Self, PerceptionError> {
        check_finite(pts)?;
        if pts.len() < 6 {
            return Err(PerceptionError::TooFewPoints {
                map: "projective",
                needed: 6,
                got: pts.len(),
            });
        }
        let (zmin, zmax) = pts.iter().fold((f64::MAX, f64::MIN), |a, p| {
            (a.0.min(p.world_m[2]), a.1.max(p.world_m[2]))
        });
        if zmax - zmin < 1e-3 {
            return Err(PerceptionError::Degenerate {
                map: "projective",
                why: "all points at one height",
            });
        }
        let ti = normaliser2(pts.iter().map(|p| p.image_px));
        let n = pts.len() as f64;
        let c = pts
            .iter()
            .fold(Vector3::zeros(), |a, p| a + Vector3::from(p.world_m))
            / n;
        let d = pts
            .iter()
            .map(|p| (Vector3::from(p.world_m) - c).norm())
            .sum::<f64>()
            / n;
        let s = if d > 1e-12 { 3f64.sqrt() / d } else { 1.0 };
        let mut tw = nalgebra::Matrix4::identity() * s;
        tw[(3, 3)] = 1.0;
        tw[(0, 3)] = -s * c.x;
        tw[(1, 3)] = -s * c.y;
        tw[(2, 3)] = -s * c.z;
        let mut a = DMatrix::zeros(2 * pts.len(), 12);
        for (j, p) in pts.iter().enumerate() {
            let x = tw * Vector4::new(p.world_m[0], p.world_m[1], p.world_m[2], 1.0);
            let q = ti * Vector3::new(p.image_px[0], p.image_px[1], 1.0);
            for k in 0..4 {
                a[(2 * j, k)] = x[k];
                a[(2 * j, 8 + k)] = -q.x * x[k];
                a[(2 * j + 1, 4 + k)] = x[k];
                a[(2 * j + 1, 8 + k)] = -q.y * x[k];
            }
        }
        let (v, ratio) = null_vector(a);
        if ratio > 0.5 {
            return Err(PerceptionError::Degenerate {
                map: "projective",
                why: "points do not fix a unique camera",
            });
        }
        let pn = Matrix3x4::from_row_slice(v.as_slice());
        let Some(ti_inv) = ti.try_inverse() else {
            return Err(PerceptionError::Degenerate {
                map: "projective",
                why: "image points coincide",
            });
        };
        let p0 = ti_inv * pn * tw;
        let p = refine_projective(p0 / p0.norm(), pts);
        Ok(Self {
            p: std::array::from_fn(|r| std::array::from_fn(|c| p[(r, c)])),
        })
    }

    /// The matrix.
    #[must_use]
    pub fn matrix(&self) -> Matrix3x4<f64> {
        Matrix3x4::from_fn(|r, c| self.p[r][c])
    }

    /// Image position of a world point (`None` at or behind the camera plane).
    #[must_use]
    pub fn project(&self, w: [f64; 3]) -> Option<[f64; 2]> {
        project_with(&self.matrix(), w)
    }

    /// The optical centre, world frame (`None` for a degenerate matrix).
    #[must_use]
    pub fn center(&self) -> Option<[f64; 3]> {
        let p = self.matrix();
        let m = p.fixed_view::<3, 3>(0, 0).into_owned();
        let c = -(m.try_inverse()? * p.column(3));
        Some([c.x, c.y, c.z])
    }

    /// The world point on the plane `z = z_m` that projects to `uv`.
    #[must_use]
    pub fn back_project(&self, uv: [f64; 2], z_m: f64) -> Option<[f64; 2]> {
        let p = self.matrix();
        let h = Matrix3::from_columns(&[
            p.column(0).into_owned(),
            p.column(1).into_owned(),
            p.column(2) * z_m + p.column(3),
        ]);
        let w = h.try_inverse()? * Vector3::new(uv[0], uv[1], 1.0);
        (w.z.abs() > 1e-15).then(|| [w.x / w.z, w.y / w.z])
    }
}

fn project_with(p: &Matrix3x4<f64>, w: [f64; 3]) -> Option<[f64; 2]> {
    let q = p * Vector4::new(w[0], w[1], w[2], 1.0);
    (q.z.abs() > 1e-15).then(|| [q.x / q.z, q.y / q.z])
}

/// Levenberg-Marquardt on the 12 entries of `P` (the scale gauge is held by the damping and a
/// renormalisation), minimising the reprojection error in pixels.
fn refine_projective(p0: Matrix3x4<f64>, pts: &[Correspondence]) -> Matrix3x4<f64> {
    let residuals = |p: &Matrix3x4<f64>| -> Option<DVector<f64>> {
        let mut r = DVector::zeros(2 * pts.len());
        for (j, c) in pts.iter().enumerate() {
            let q = project_with(p, c.world_m)?;
            r[2 * j] = q[0] - c.image_px[0];
            r[2 * j + 1] = q[1] - c.image_px[1];
        }
        Some(r)
    };
    let Some(mut r) = residuals(&p0) else {
        return p0;
    };
    let mut p = p0;
    let mut lambda = 1e-3;
    for _ in 0..50 {
        let mut jac = DMatrix::zeros(r.len(), 12);
        for k in 0..12 {
            let mut pk = p;
            let h = 1e-7 * p.norm().max(1e-12);
            pk[(k / 4, k % 4)] += h;
            let Some(rk) = residuals(&pk) else {
                return p;
            };
            jac.set_column(k, &((rk - &r) / h));
        }
        let jtj = jac.transpose() * &jac;
        let jtr = jac.transpose() * &r;
        let mut improved = false;
        for _ in 0..8 {
            let mut a = jtj.clone();
            for i in 0..12 {
                a[(i, i)] += lambda * (jtj[(i, i)] + 1e-12);
            }
            let Some(step) = a.lu().solve(&(-&jtr)) else {
                lambda *= 10.0;
                continue;
            };
            let mut cand = p;
            for k in 0..12 {
                cand[(k / 4, k % 4)] += step[k];
            }
            cand /= cand.norm();
            if let Some(rc) = residuals(&cand)
                && rc.norm_squared() < r.norm_squared()
            {
                let gain = r.norm_squared() - rc.norm_squared();
                p = cand;
                r = rc;
                lambda = (lambda * 0.3).max(1e-12);
                improved = gain > 1e-14;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    p
}

/// Which plane map a calibration uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MapKind {
    /// The paper's eq. (1).
    Affine,
    /// The normalised-DLT homography.
    Homography,
}

impl MapKind {
    /// `"affine"` or `"homography"`.
    #[must_use]
    pub const fn as_str(self) -> &'static str {
        match self {
            Self::Affine => "affine",
            Self::Homography => "homography",
        }
    }
}

/// A solved calibration: both plane maps, the projective camera when points at several heights
/// were given, the held-out residuals and the choice between the plane maps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// Image size the calibration is for, pixels.
    pub resolution: [u32; 2],
    /// Height of the plane the plane maps map to (the plane of the calibration points), metres.
    pub plane_z_m: f64,
    /// The paper's map.
    pub affine: AffineMap,
    /// The homography, when at least 4 plane points were given.
    pub homography: Option<Homography>,
    /// The full camera, when the points span several heights.
    pub projective: Option<Projective>,
    /// The better plane map on the held-out points.
    pub map: MapKind,
    /// RMS world error of the affine map on the held-out points, metres.
    pub affine_residual_m: f64,
    /// RMS world error of the homography on the held-out points, metres.
    pub homography_residual_m: Option<f64>,
    /// RMS reprojection error of the projective camera on the held-out points, pixels.
    pub projective_residual_px: Option<f64>,
    /// Largest distance at the four image corners between the affine map and the better model of
    /// the plane (projective camera, else homography), metres.
    pub affine_corner_error_m: Option<f64>,
    /// The points fitted and held out (kept so a saved calibration can be re-checked).
    pub fit_points: Vec<Correspondence>,
    /// See [`Calibration::fit_points`].
    pub held_out: Vec<Correspondence>,
}

impl Calibration {
    /// Solves every map from `fit` and scores them on `held_out`. The plane maps use the points
    /// of `fit` at the lowest height (within 1 mm); the projective camera uses all of them.
    ///
    /// # Errors
    /// As [`AffineMap::fit`]; [`PerceptionError::TooFewPoints`] when no held-out point lies on
    /// the calibration plane. A
    /// homography or projective fit that fails is left out, not an error.
    pub fn solve(
        fit: &[Correspondence],
        held_out: &[Correspondence],
        resolution: [u32; 2],
    ) -> Result<Self, PerceptionError> {
        check_finite(fit)?;
        check_finite(held_out)?;
        let plane_z_m = fit
            .iter()
            .map(|p| p.world_m[2])
            .fold(f64::INFINITY, f64::min);
        if held_out.is_empty() || !plane_z_m.is_finite() {
            return Err(PerceptionError::TooFewPoints {
                map: "held-out",
                needed: 1,
                got: held_out.len(),
            });
        }
        let on_plane = |p: &&Correspondence| (p.world_m[2] - plane_z_m).abs() < 1e-3;
        let plane: Vec<Correspondence> = fit.iter().filter(on_plane).copied().collect();
        let plane_held: Vec<Correspondence> = held_out.iter().filter(on_plane).copied().collect();
        if plane_held.is_empty() {
            return Err(PerceptionError::TooFewPoints {
                map: "held-out (on the calibration plane)",
                needed: 1,
                got: 0,
            });
        }
        let affine = AffineMap::fit(&plane)?;
        let homography = Homography::fit(&plane).ok();
        let projective = Projective::fit(fit).ok();
        let rms = |f: &dyn Fn([f64; 2]) -> [f64; 2]| -> f64 {
            let s: f64 = plane_held
                .iter()
                .map(|p| {
                    let w = f(p.image_px);
                    (w[0] - p.world_m[0]).powi(2) + (w[1] - p.world_m[1]).powi(2)
                })
                .sum();
            (s / plane_held.len() as f64).sqrt()
        };
        let affine_residual_m = rms(&|uv| affine.image_to_world(uv));
        let homography_residual_m = homography.map(|h| rms(&|uv| h.image_to_world(uv)));
        let projective_residual_px = projective.map(|p| {
            let s: f64 = held_out
                .iter()
                .map(|c| {
                    p.project(c.world_m).map_or(f64::INFINITY, |q| {
                        (q[0] - c.image_px[0]).powi(2) + (q[1] - c.image_px[1]).powi(2)
                    })
                })
                .sum();
            (s / held_out.len() as f64).sqrt()
        });
        let map = match homography_residual_m {
            Some(h) if h < affine_residual_m => MapKind::Homography,
            _ => MapKind::Affine,
        };
        let [w, hgt] = resolution.map(f64::from);
        let corners = [[0.0, 0.0], [w, 0.0], [w, hgt], [0.0, hgt]];
        let reference = |uv: [f64; 2]| -> Option<[f64; 2]> {
            projective
                .and_then(|p| p.back_project(uv, plane_z_m))
                .or_else(|| homography.map(|h| h.image_to_world(uv)))
        };
        let affine_corner_error_m = corners
            .iter()
            .map(|&c| {
                reference(c).map(|r| {
                    let a = affine.image_to_world(c);
                    (a[0] - r[0]).hypot(a[1] - r[1])
                })
            })
            .try_fold(0.0f64, |m, e| e.map(|e| m.max(e)));
        Ok(Self {
            resolution,
            plane_z_m,
            affine,
            homography,
            projective,
            map,
            affine_residual_m,
            homography_residual_m,
            projective_residual_px,
            affine_corner_error_m,
            fit_points: fit.to_vec(),
            held_out: held_out.to_vec(),
        })
    }

    /// The chosen plane map applied to an image point: world `(x, y)` on the plane
    /// `z = plane_z_m`.
    #[must_use]
    pub fn image_to_plane(&self, uv: [f64; 2]) -> [f64; 2] {
        match (self.map, &self.homography) {
            (MapKind::Homography, Some(h)) => h.image_to_world(uv),
            _ => self.affine.image_to_world(uv),
        }
    }

    /// The held-out residual of the chosen map, metres.
    #[must_use]
    pub fn residual_m(&self) -> f64 {
        match (self.map, self.homography_residual_m) {
            (MapKind::Homography, Some(r)) => r,
            _ => self.affine_residual_m,
        }
    }

    /// Reads a calibration saved as JSON.
    ///
    /// # Errors
    /// [`PerceptionError::BadCalibration`] when the text is not a calibration.
    pub fn from_json(text: &str, source_name: &str) -> Result<Self, PerceptionError> {
        serde_json::from_str(text).map_err(|e| PerceptionError::BadCalibration {
            source_name: source_name.to_owned(),
            message: e.to_string(),
        })
    }

    /// The calibration as pretty JSON (what [`Calibration::from_json`] reads).
    #[must_use]
    pub fn to_json(&self) -> String {
        // Serialising plain numbers, vectors and enums cannot fail; an empty string if it did.
        serde_json::to_string_pretty(self).unwrap_or_default()
    }
}

/// Settings for [`find_marker`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MarkerConfig {
    /// Pixels at or above this grey level seed the marker.
    pub min_grey: u8,
    /// The marker blob must have at least this many seed pixels.
    pub min_pixels: usize,
    /// And at most this many.
    pub max_pixels: usize,
}

impl Default for MarkerConfig {
    fn default() -> Self {
        Self {
            min_grey: 240,
            min_pixels: 4,
            max_pixels: 2000,
        }
    }
}

/// Finds the pusher's bright marker: the largest 8-connected blob of pixels at or above
/// `min_grey`, located to a fraction of a pixel by the centroid of its coverage (grey level scaled
/// between the local background and the marker's own level).
///
/// # Errors
/// [`PerceptionError::MarkerNotFound`] when no blob has a plausible size.
pub fn find_marker(img: &GrayImage, cfg: &MarkerConfig) -> Result<[f64; 2], PerceptionError> {
    use imageproc::region_labelling::{Connectivity, connected_components};
    let (w, h) = img.dimensions();
    if w == 0 || h == 0 {
        return Err(PerceptionError::MarkerNotFound { why: "empty image" });
    }
    // Label only the bounding box of the bright pixels (usually a few dozen).
    let (mut bx0, mut by0, mut bx1, mut by1) = (u32::MAX, u32::MAX, 0, 0);
    // The pixels only: an image's buffer may be longer.
    let pixels = &img.as_raw()[..w as usize * h as usize];
    for (y, row) in pixels.chunks_exact(w as usize).enumerate() {
        // Most rows hold no bright pixel: one pass over the row tells.
        if row.iter().fold(0u8, |m, &p| m.max(p)) < cfg.min_grey {
            continue;
        }
        let first = row.iter().position(|&p| p >= cfg.min_grey).unwrap_or(0);
        let last = row.iter().rposition(|&p| p >= cfg.min_grey).unwrap_or(0);
        bx0 = bx0.min(first as u32);
        bx1 = bx1.max(last as u32);
        by0 = by0.min(y as u32);
        by1 = by1.max(y as u32);
    }
    if bx0 > bx1 {
        return Err(PerceptionError::MarkerNotFound {
            why: "no pixel is bright enough",
        });
    }
    let crop = image::imageops::crop_imm(img, bx0, by0, bx1 - bx0 + 1, by1 - by0 + 1).to_image();
    let seeds = imageproc::contrast::threshold(
        &crop,
        cfg.min_grey.saturating_sub(1),
        imageproc::contrast::ThresholdType::Binary,
    );
    let labels = connected_components(&seeds, Connectivity::Eight, image::Luma([0u8]));
    let mut count: std::collections::HashMap<u32, (usize, [u32; 4])> =
        std::collections::HashMap::new();
    for (x, y, l) in labels.enumerate_pixels() {
        if l[0] == 0 {
            continue;
        }
        let (x, y) = (x + bx0, y + by0);
        let e = count.entry(l[0]).or_insert((0, [x, y, x, y]));
        e.0 += 1;
        e.1 = [e.1[0].min(x), e.1[1].min(y), e.1[2].max(x), e.1[3].max(y)];
    }
    let best = count
        .iter()
        .filter(|(_, (n, _))| *n >= cfg.min_pixels && *n <= cfg.max_pixels)
        .max_by_key(|(l, (n, _))| (*n, std::cmp::Reverse(**l)));
    let Some((_, (_, bb))) = best else {
        return Err(PerceptionError::MarkerNotFound {
            why: if count.is_empty() {
                "no pixel is bright enough"
            } else {
                "no bright blob of a marker's size"
            },
        });
    };
    // Window: the blob's box grown by 2 px, so its ring stays on the pusher around the marker.
    // Background: the ring's median.
    let x0 = bb[0].saturating_sub(2);
    let y0 = bb[1].saturating_sub(2);
    let x1 = (bb[2] + 2).min(w - 1);
    let y1 = (bb[3] + 2).min(h - 1);
    let mut ring: Vec<u8> = Vec::new();
    let mut peak = 0u8;
    for y in y0..=y1 {
        for x in x0..=x1 {
            let g = img.get_pixel(x, y)[0];
            peak = peak.max(g);
            if x == x0 || x == x1 || y == y0 || y == y1 {
                ring.push(g);
            }
        }
    }
    ring.sort_unstable();
    let bg = f64::from(ring.get(ring.len() / 2).copied().unwrap_or(0));
    let top = f64::from(peak);
    if top - bg < 10.0 {
        return Err(PerceptionError::MarkerNotFound {
            why: "the bright blob has no contrast to its surroundings",
        });
    }
    let (mut sw, mut su, mut sv) = (0.0, 0.0, 0.0);
    for y in y0..=y1 {
        for x in x0..=x1 {
            let g = f64::from(img.get_pixel(x, y)[0]);
            let c = ((g - bg) / (top - bg)).clamp(0.0, 1.0);
            // Ignore faint pixels so noise on the background does not pull the centroid.
            let c = if c < 0.15 { 0.0 } else { c };
            sw += c;
            su += c * (f64::from(x) + 0.5);
            sv += c * (f64::from(y) + 0.5);
        }
    }
    if sw <= 0.0 {
        return Err(PerceptionError::MarkerNotFound {
            why: "empty marker window",
        });
    }
    Ok([su / sw, sv / sw])
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A pinhole 1.2 m over (0.45, 0), tilted 6 degrees, f = 554 px.
    fn camera() -> Matrix3x4<f64> {
        let k = Matrix3::new(554.0, 0.0, 320.0, 0.0, 554.0, 240.0, 0.0, 0.0, 1.0);
        let down = Matrix3::new(0.0, -1.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, -1.0);
        let (s, c) = 6f64.to_radians().sin_cos();
        let r = Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c) * down;
        let t = -(r * Vector3::new(0.45, 0.0, 1.2));
        let mut rt = Matrix3x4::zeros();
        rt.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
        rt.fixed_view_mut::<3, 1>(0, 3).copy_from(&t);
        k * rt
    }

    fn pts(p: &Matrix3x4<f64>, z: &[f64]) -> Vec<Correspondence> {
        let mut out = Vec::new();
        for &zz in z {
            for i in 0..4 {
                for j in 0..3 {
                    let w = [
                        0.25 + 0.13 * f64::from(i),
                        -0.25 + 0.21 * f64::from(j) + 0.01 * zz,
                        zz,
                    ];
                    let q = project_with(p, w).unwrap();
                    out.push(Correspondence {
                        world_m: w,
                        image_px: q,
                    });
                }
            }
        }
        out
    }

    #[test]
    fn exact_data_is_fitted_exactly() {
        let p = camera();
        let plane = pts(&p, &[0.02]);
        let h = Homography::fit(&plane).unwrap();
        for c in &plane {
            let w = h.image_to_world(c.image_px);
            assert!((w[0] - c.world_m[0]).hypot(w[1] - c.world_m[1]) < 1e-9);
        }
        let all = pts(&p, &[0.02, 0.1, 0.25]);
        let cam = Projective::fit(&all).unwrap();
        let pn = p / p.norm();
        let fitted = cam.matrix();
        let sign = if (fitted - pn).norm() < (fitted + pn).norm() {
            1.0
        } else {
            -1.0
        };
        assert!((fitted * sign - pn).norm() < 1e-9, "{fitted} vs {pn}");
        let c = cam.center().unwrap();
        assert!((c[0] - 0.45).abs() < 1e-6 && c[1].abs() < 1e-6 && (c[2] - 1.2).abs() < 1e-6);
        let back = cam
            .back_project(all[20].image_px, all[20].world_m[2])
            .unwrap();
        assert!((back[0] - all[20].world_m[0]).hypot(back[1] - all[20].world_m[1]) < 1e-9);
    }

    #[test]
    fn affine_is_exact_for_three_points_and_worse_than_the_homography_when_tilted() {
        let p = camera();
        let plane = pts(&p, &[0.02]);
        let three = [plane[0], plane[5], plane[10]];
        let a3 = AffineMap::fit(&three).unwrap();
        for c in &three {
            let w = a3.image_to_world(c.image_px);
            assert!((w[0] - c.world_m[0]).hypot(w[1] - c.world_m[1]) < 1e-9);
        }
        let cal = Calibration::solve(&plane[..8], &plane[8..], [640, 480]).unwrap();
        assert_eq!(cal.map, MapKind::Homography);
        assert!(cal.homography_residual_m.unwrap() < 1e-9);
        assert!(cal.affine_residual_m > 1e-4);
        // The last row of A is 0 0 1 (eq. 1 is affine).
        let r = cal.affine.a[2];
        assert!(r[0].abs() < 1e-12 && r[1].abs() < 1e-12 && (r[2] - 1.0).abs() < 1e-12);
        // JSON keeps every number to within an ulp or so.
        let back = Calibration::from_json(&cal.to_json(), "mem").unwrap();
        assert_eq!(back.map, cal.map);
        assert_eq!(back.fit_points.len(), cal.fit_points.len());
        let uv = [100.0, 400.0];
        let (a, b) = (back.image_to_plane(uv), cal.image_to_plane(uv));
        assert!((a[0] - b[0]).abs() < 1e-12 && (a[1] - b[1]).abs() < 1e-12);
    }

    #[test]
    fn coplanar_points_refuse_the_projective_camera() {
        let plane = pts(&camera(), &[0.02]);
        assert!(matches!(
            Projective::fit(&plane),
            Err(PerceptionError::Degenerate { .. })
        ));
    }

    #[test]
    fn garbage_calibration_files_get_an_error_naming_the_file_and_the_place() {
        for (text, says) in [
            ("", "EOF while parsing"),
            ("\u{89}PNG not a calibration", "expected value at line 1"),
            (
                "{\"resolution\": [640, 480],\n \"plane_z_m\": ",
                "EOF while parsing",
            ),
            ("{\"resolution\": 3}", "invalid type"),
            ("[1, 2, 3]", "invalid type"),
            ("{\"resolution\": [640, 480]}", "missing field"),
        ] {
            let e = Calibration::from_json(text, "lab/cal.json").unwrap_err();
            let msg = e.to_string();
            assert!(matches!(e, PerceptionError::BadCalibration { .. }), "{msg}");
            assert!(
                msg.starts_with("calibration lab/cal.json: ") && msg.contains(says),
                "{text:?}: {msg}"
            );
        }
    }
}
