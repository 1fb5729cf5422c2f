//! The simulated overhead camera: a pinhole camera over the table centre, looking down (with an
//! optional tilt), rendering a grey image of a [`Scene`] snapshot.
//!
//! The renderer never touches the physics world: [`Scene::from_sim`] copies what the camera
//! sees (box poses and sizes, the pusher) out of a [`Sim`], and [`Renderer::render`] draws that
//! plain snapshot. A [`SimCamera`] implements [`slp_hal::Camera`] by rendering the newest
//! snapshot it was handed ([`SimCamera::set_scene`]); whoever owns the `Sim` (the control thread
//! through [`crate::SimArm`], or the caller between runs) takes the snapshots, so no lock is ever
//! taken on the control path.
//!
//! What is drawn, back to front: a dark floor, the table top (a mid grey), each box's visible side
//! faces (each with its own Lambert shade) and its top face (bright), then the pusher sphere (a
//! grey disc) with a bright circular marker at its centre, the point calibration measures. Edges
//! are anti-aliased: each polygon is filled by scanlines with exact horizontal coverage on
//! [`SUBSAMPLES`] sub-rows per pixel row, and the faces of one box are accumulated together before
//! they are composited, so shared edges do not leak the background. Then a linear lighting
//! falloff, an optional Gaussian blur and near-Gaussian noise from the scenario seed (deterministic:
//! same seed, same scene, same frame index, same bytes).
//!
//! # Frames
//! World frame as everywhere (z up, table top at z = 0). Image coordinates are continuous pixels:
//! pixel `(i, j)` covers `[i, i + 1) x [j, j + 1)`, so its centre is `(i + 0.5, j + 0.5)`; `u`
//! grows to the right, `v` downwards. Looking straight down, image right is world -y and image
//! up is world +x (away from the robot base).
//!
//! ```
//! use slp_sim::camera::{CameraModel, Renderer, Scene, SceneBox};
//! use slp_sim::scenario::Scenario;
//! use slp_hal::{GrayFrame, PlanarPose};
//!
//! let s = Scenario::builtin("one-box")?;
//! let mut r = Renderer::new(&s.camera, &s.table, s.seed)?;
//! let scene = Scene {
//!     boxes: vec![SceneBox { pose: PlanarPose::new(0.45, 0.0, 0.3), size_m: [0.1, 0.06, 0.05], base_z_m: 0.0 }],
//!     pusher: None,
//!     stamp_ns: 0,
//! };
//! let mut frame = GrayFrame::default();
//! r.render(&scene, &mut frame);
//! assert_eq!(frame.pixels.len(), 640 * 480);
//! // The box sits under the optical axis: the image centre is its bright top face.
//! assert!(frame.pixels[240 * 640 + 320] > 180);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use std::time::Duration;

use nalgebra::{Matrix3, Matrix3x4, Vector3};
use slp_hal::math::SplitMix64;
use slp_hal::{Camera, CameraInfo, ErrorKind, GrayFrame, PlanarPose, TimestampNs};

use crate::Sim;
use crate::scenario::{CameraSpec, Scenario, TableSpec};

/// Sub-rows per pixel row in the scanline fill (vertical anti-aliasing).
pub const SUBSAMPLES: usize = 8;

/// Grey level of the floor around the table (before lighting and noise).
pub const FLOOR_GREY: f64 = 25.0;
/// Grey level of the table top.
pub const TABLE_GREY: f64 = 70.0;
/// Grey level of a box's top face.
pub const BOX_TOP_GREY: f64 = 215.0;
/// Grey level range of the side faces: `SIDE_GREY_MID +- SIDE_GREY_SPREAD` by their normal.
pub const SIDE_GREY_MID: f64 = 145.0;
/// See [`SIDE_GREY_MID`].
pub const SIDE_GREY_SPREAD: f64 = 20.0;
/// Grey level of the pusher sphere.
pub const PUSHER_GREY: f64 = 110.0;
/// Grey level of the calibration marker on the pusher.
pub const MARKER_GREY: f64 = 255.0;
/// Marker radius as a fraction of the pusher radius.
pub const MARKER_RADIUS_FRACTION: f64 = 0.6;

/// Errors of the simulated camera.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SimCameraError {
    /// A camera parameter cannot be used.
    #[error("camera `{field}` = {value} cannot be used ({why})")]
    BadSpec {
        /// The scenario key.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What is wrong with it.
        why: &'static str,
    },
    /// `capture` was called before any scene snapshot was given.
    #[error("the simulated camera has no scene snapshot to render yet")]
    NoScene,
    /// The snapshot held was taken before the stamp asked for, and no newer one can arrive while
    /// the camera is being asked (its owner hands snapshots with [`SimCamera::set_scene`]).
    #[error("the scene snapshot at {scene_ns} ns is older than the {not_before_ns} ns asked for")]
    Stale {
        /// The earliest exposure asked for, ns of simulated time.
        not_before_ns: TimestampNs,
        /// The snapshot's stamp, ns of simulated time.
        scene_ns: TimestampNs,
    },
}

impl slp_hal::Error for SimCameraError {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::BadSpec { .. } => ErrorKind::Configuration,
            Self::NoScene => ErrorKind::InvalidState,
            Self::Stale { .. } => ErrorKind::Timeout,
        }
    }
}

/// One box as the camera sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SceneBox {
    /// Footprint centre and yaw, world frame.
    pub pose: PlanarPose,
    /// Length (body x), breadth (body y), height, metres.
    pub size_m: [f64; 3],
    /// Height of the bottom face above the table top, metres.
    pub base_z_m: f64,
}

impl SceneBox {
    /// The eight corners, world frame: bottom four then top four, counter-clockwise from body
    /// `(+l/2, +b/2)`.
    #[must_use]
    pub fn corners(&self) -> [Vector3<f64>; 8] {
        let [l, b, h] = self.size_m;
        let body = [
            [l / 2.0, b / 2.0],
            [-l / 2.0, b / 2.0],
            [-l / 2.0, -b / 2.0],
            [l / 2.0, -b / 2.0],
        ];
        let mut out = [Vector3::zeros(); 8];
        for (k, p) in body.iter().enumerate() {
            let w = self.pose.transform_point(*p);
            out[k] = Vector3::new(w[0], w[1], self.base_z_m);
            out[k + 4] = Vector3::new(w[0], w[1], self.base_z_m + h);
        }
        out
    }
}

/// The pusher as the camera sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScenePusher {
    /// Sphere centre, world frame, metres.
    pub center_m: Vector3<f64>,
    /// Sphere radius, metres.
    pub radius_m: f64,
}

/// A plain snapshot of what the camera can see. It holds the truth; it belongs to the simulator's
/// side and is never an input of perception (perception gets only the rendered image).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Scene {
    /// The boxes, in scenario order.
    pub boxes: Vec<SceneBox>,
    /// The pusher, if it is to be drawn.
    pub pusher: Option<ScenePusher>,
    /// Simulated time of the snapshot.
    pub stamp_ns: TimestampNs,
}

impl Scene {
    /// Copies the camera's view of `sim` (built from `scenario`, which gives the box sizes).
    /// Allocates.
    #[must_use]
    pub fn from_sim(sim: &Sim, scenario: &Scenario) -> Self {
        let boxes = (0..sim.num_boxes().min(scenario.boxes.len()))
            .map(|i| {
                let size_m = scenario.boxes[i].size_m;
                SceneBox {
                    pose: sim.box_pose(i),
                    size_m,
                    base_z_m: (sim.box_height_m(i) - size_m[2] / 2.0).max(0.0),
                }
            })
            .collect();
        Self {
            boxes,
            pusher: Some(ScenePusher {
                center_m: sim.pusher_position_world(),
                radius_m: sim.pusher_radius_m(),
            }),
            stamp_ns: sim.time_ns(),
        }
    }
}

/// The simulated camera's geometry: intrinsics and pose. This is the truth the calibration
/// estimates; perception does not read it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraModel {
    /// Focal length in pixels (square pixels).
    pub focal_px: f64,
    /// Principal point, pixels.
    pub principal_px: [f64; 2],
    /// Width and height, pixels.
    pub resolution: [u32; 2],
    /// Rotation world -> camera (camera z along the optical axis, x along image u, y along v).
    pub r_cam_world: Matrix3<f64>,
    /// Optical centre, world frame.
    pub center_world_m: Vector3<f64>,
}

impl CameraModel {
    /// The camera of `spec` over the centre of `table`.
    ///
    /// # Errors
    /// [`SimCameraError::BadSpec`] for a non-positive height or resolution, or a field of view or
    /// tilt out of range (scenario validation already refuses these; this guards hand-made specs).
    pub fn new(spec: &CameraSpec, table: &TableSpec) -> Result<Self, SimCameraError> {
        let bad = |field, value, why| Err(SimCameraError::BadSpec { field, value, why });
        if !(spec.height_m.is_finite() && spec.height_m > 0.0) {
            return bad("height", spec.height_m, "must be positive");
        }
        if !(spec.fov_deg.is_finite() && spec.fov_deg > 0.0 && spec.fov_deg < 180.0) {
            return bad("fov_deg", spec.fov_deg, "must be in (0, 180)");
        }
        if !(spec.tilt_deg.is_finite() && spec.tilt_deg.abs() < 90.0) {
            return bad("tilt_deg", spec.tilt_deg, "must be in (-90, 90)");
        }
        let [w, h] = spec.resolution;
        if w == 0 || h == 0 || u64::from(w) * u64::from(h) > 1 << 26 {
            return bad(
                "resolution",
                f64::from(w.min(h)),
                "must be positive and at most 64 Mpx",
            );
        }
        let focal_px = f64::from(w) / 2.0 / (spec.fov_deg.to_radians() / 2.0).tan();
        // Straight down: camera x = world -y, camera y = world -x, camera z = world -z.
        let down = Matrix3::new(0.0, -1.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, -1.0);
        let (s, c) = spec.tilt_deg.to_radians().sin_cos();
        let tilt = Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c);
        Ok(Self {
            focal_px,
            principal_px: [f64::from(w) / 2.0, f64::from(h) / 2.0],
            resolution: [w, h],
            r_cam_world: tilt * down,
            center_world_m: Vector3::new(table.center[0], table.center[1], spec.height_m),
        })
    }

    /// The point in camera coordinates.
    #[must_use]
    pub fn to_camera(&self, p_world: &Vector3<f64>) -> Vector3<f64> {
        self.r_cam_world * (p_world - self.center_world_m)
    }

    /// Projects a world point to image coordinates; `None` behind (or within 1 cm of) the
    /// optical centre.
    #[must_use]
    pub fn project(&self, p_world: &Vector3<f64>) -> Option<[f64; 2]> {
        let pc = self.to_camera(p_world);
        (pc.z > 0.01).then(|| {
            [
                self.focal_px * pc.x / pc.z + self.principal_px[0],
                self.focal_px * pc.y / pc.z + self.principal_px[1],
            ]
        })
    }

    /// The 3x4 projection matrix `K [R | -R C]` (up to scale), for tests of the calibration.
    #[must_use]
    pub fn projection_matrix(&self) -> Matrix3x4<f64> {
        let k = Matrix3::new(
            self.focal_px,
            0.0,
            self.principal_px[0],
            0.0,
            self.focal_px,
            self.principal_px[1],
            0.0,
            0.0,
            1.0,
        );
        let t = -(self.r_cam_world * self.center_world_m);
        let mut rt = Matrix3x4::zeros();
        rt.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.r_cam_world);
        rt.fixed_view_mut::<3, 1>(0, 3).copy_from(&t);
        k * rt
    }

    /// Whether a world point projects inside the image.
    #[must_use]
    pub fn sees(&self, p_world: &Vector3<f64>) -> bool {
        self.project(p_world).is_some_and(|[u, v]| {
            u >= 0.0
                && v >= 0.0
                && u < f64::from(self.resolution[0])
                && v < f64::from(self.resolution[1])
        })
    }
}

/// Deterministic pixel noise from the shared seeded generator.
#[derive(Debug, Clone)]
struct Noise {
    rng: SplitMix64,
}

impl Noise {
    fn new(seed: u64) -> Self {
        Self {
            rng: SplitMix64::new(seed ^ 0x9E37_79B9_7F4A_7C15),
        }
    }

    fn next_u64(&mut self) -> u64 {
        self.rng.next_u64()
    }

    /// A unit-variance deviate, approximately normal: the sum of four 16-bit uniforms from one
    /// 64-bit draw (Irwin-Hall, centred and scaled). A tenth of Box-Muller's cost, which matters
    /// at 300 000 pixels a frame.
    fn normal(&mut self) -> f32 {
        let z = self.next_u64();
        let sum = (z & 0xFFFF) + ((z >> 16) & 0xFFFF) + ((z >> 32) & 0xFFFF) + (z >> 48);
        // Four uniforms on [0, 1): mean 2, variance 4 / 12.
        const SCALE: f32 = 1.732_050_8 / 65_536.0; // sqrt(3) per unit of the 16-bit sum
        (sum as f32 - 2.0 * 65_535.0) * SCALE
    }
}

/// Coverage and colour accumulated for one object (a set of polygons that do not overlap in the
/// image), over a bounding box of rows and columns.
#[derive(Debug, Default, Clone)]
struct Accum {
    x0: usize,
    y0: usize,
    w: usize,
    h: usize,
    cov: Vec<f32>,
    col: Vec<f32>,
}

impl Accum {
    fn reset(&mut self, bbox: [usize; 4]) {
        let [x0, y0, x1, y1] = bbox;
        self.x0 = x0;
        self.y0 = y0;
        self.w = x1.saturating_sub(x0);
        self.h = y1.saturating_sub(y0);
        let n = self.w * self.h;
        self.cov.clear();
        self.cov.resize(n, 0.0);
        self.col.clear();
        self.col.resize(n, 0.0);
    }
}

/// Renders [`Scene`]s into grey frames. Holds its buffers, so rendering allocates only when the
/// first frame is drawn.
#[derive(Debug, Clone)]
pub struct Renderer {
    model: CameraModel,
    spec: CameraSpec,
    table: TableSpec,
    seed: u64,
    frame_index: u64,
    image: Vec<f32>,
    tmp: Vec<f32>,
    acc: Accum,
}

impl Renderer {
    /// A renderer for the camera `spec` over `table`; `seed` drives the noise.
    ///
    /// # Errors
    /// As [`CameraModel::new`], and [`SimCameraError::BadSpec`] for negative noise or blur or a
    /// lighting gradient outside [0, 1].
    pub fn new(spec: &CameraSpec, table: &TableSpec, seed: u64) -> Result<Self, SimCameraError> {
        let model = CameraModel::new(spec, table)?;
        let bad = |field, value, why| Err(SimCameraError::BadSpec { field, value, why });
        if !(spec.noise_std.is_finite() && spec.noise_std >= 0.0) {
            return bad("noise_std", spec.noise_std, "must not be negative");
        }
        if !(spec.blur_px.is_finite() && (0.0..=50.0).contains(&spec.blur_px)) {
            return bad("blur_px", spec.blur_px, "must be in [0, 50]");
        }
        if !(spec.lighting_gradient.is_finite() && (0.0..=1.0).contains(&spec.lighting_gradient)) {
            return bad(
                "lighting_gradient",
                spec.lighting_gradient,
                "must be in [0, 1]",
            );
        }
        Ok(Self {
            model,
            spec: *spec,
            table: *table,
            seed,
            frame_index: 0,
            image: Vec::new(),
            tmp: Vec::new(),
            acc: Accum::default(),
        })
    }

    /// The camera geometry (truth).
    #[must_use]
    pub fn model(&self) -> &CameraModel {
        &self.model
    }

    /// Frame resolution.
    #[must_use]
    pub fn info(&self) -> CameraInfo {
        CameraInfo {
            width_px: self.model.resolution[0],
            height_px: self.model.resolution[1],
        }
    }

    /// Renders `scene` into `frame` (reusing its buffer). Each call draws fresh noise: the n-th
    /// frame of a renderer is a function of the seed, n and the scene only.
    ///
    /// # Real-time
    /// Allocates on the first call only; a 640 x 480 frame takes a few milliseconds.
    pub fn render(&mut self, scene: &Scene, frame: &mut GrayFrame) {
        let [w, h] = self.model.resolution;
        let (wu, hu) = (w as usize, h as usize);
        self.image.clear();
        self.image.resize(wu * hu, FLOOR_GREY as f32);

        // The table.
        let [x0, y0, x1, y1] = self.table.bounds();
        let table = [
            Vector3::new(x0, y0, 0.0),
            Vector3::new(x1, y0, 0.0),
            Vector3::new(x1, y1, 0.0),
            Vector3::new(x0, y1, 0.0),
        ];
        let mut poly: Vec<[f64; 2]> = Vec::with_capacity(40);
        if self.project_all(&table, &mut poly) {
            self.begin(&poly);
            self.add_polygon(&poly, TABLE_GREY);
            self.composite();
        }

        // Boxes, farthest from the camera first so nearer ones paint over.
        let mut order: Vec<(f64, usize)> = scene
            .boxes
            .iter()
            .enumerate()
            .map(|(i, b)| {
                let c = Vector3::new(b.pose.x_m, b.pose.y_m, b.base_z_m + b.size_m[2] / 2.0);
                (-(c - self.model.center_world_m).norm(), i)
            })
            .collect();
        order.sort_by(|a, b| a.0.total_cmp(&b.0));
        let light = Vector3::new(0.5, 0.3, 0.0).normalize();
        for &(_, i) in &order {
            let b = &scene.boxes[i];
            if !(b.pose.is_finite() && b.size_m.iter().all(|s| s.is_finite() && *s > 0.0)) {
                continue;
            }
            let c = b.corners();
            let mut all = Vec::with_capacity(8);
            if !self.project_all(&c, &mut all) {
                continue;
            }
            self.begin(&all);
            // Side faces: bottom k, k+1 and top k+1, k. Visible when the camera is on the outer
            // side of the face's plane.
            for k in 0..4 {
                let k1 = (k + 1) % 4;
                let mid = (c[k] + c[k1]) / 2.0;
                let n = Vector3::new(mid.x - b.pose.x_m, mid.y - b.pose.y_m, 0.0).normalize();
                if (self.model.center_world_m - mid).dot(&n) <= 1e-9 {
                    continue;
                }
                let shade = SIDE_GREY_MID + SIDE_GREY_SPREAD * n.dot(&light);
                poly.clear();
                poly.extend_from_slice(&[all[k], all[k1], all[k1 + 4], all[k + 4]]);
                self.add_polygon(&poly, shade);
            }
            if self.model.center_world_m.z > b.base_z_m + b.size_m[2] {
                poly.clear();
                poly.extend_from_slice(&all[4..8]);
                self.add_polygon(&poly, BOX_TOP_GREY);
            }
            self.composite();
        }

        // The pusher: a sphere (drawn as its projected disc) with a flat marker at its centre.
        if let Some(p) = &scene.pusher
            && p.center_m.iter().all(|v| v.is_finite())
            && p.radius_m > 0.0
            && let Some(c) = self.model.project(&p.center_m)
        {
            let pc = self.model.to_camera(&p.center_m);
            let r_px = self.model.focal_px * p.radius_m / pc.z;
            poly.clear();
            for k in 0..32 {
                let a = std::f64::consts::TAU * f64::from(k) / 32.0;
                poly.push([c[0] + r_px * a.cos(), c[1] + r_px * a.sin()]);
            }
            self.begin(&poly);
            self.add_polygon(&poly, PUSHER_GREY);
            self.composite();
            let mut disc = Vec::with_capacity(32);
            let rm = p.radius_m * MARKER_RADIUS_FRACTION;
            for k in 0..32 {
                let a = std::f64::consts::TAU * f64::from(k) / 32.0;
                disc.push(p.center_m + Vector3::new(rm * a.cos(), rm * a.sin(), 0.0));
            }
            if self.project_all(&disc, &mut poly) {
                self.begin(&poly);
                self.add_polygon(&poly, MARKER_GREY);
                self.composite();
            }
        }

        self.post_process();
        frame.width_px = w;
        frame.height_px = h;
        frame.stamp_ns = scene.stamp_ns;
        frame.pixels.clear();
        frame
            .pixels
            .extend(self.image.iter().map(|v| v.round().clamp(0.0, 255.0) as u8));
        self.frame_index += 1;
    }

    /// Projects every point; false if one is behind the camera.
    fn project_all(&self, pts: &[Vector3<f64>], out: &mut Vec<[f64; 2]>) -> bool {
        out.clear();
        for p in pts {
            match self.model.project(p) {
                Some(q) => out.push(q),
                None => return false,
            }
        }
        true
    }

    /// Starts an object covering (at most) the bounding box of `pts`.
    fn begin(&mut self, pts: &[[f64; 2]]) {
        let [w, h] = self.model.resolution;
        let (mut xmin, mut ymin, mut xmax, mut ymax) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for p in pts {
            xmin = xmin.min(p[0]);
            xmax = xmax.max(p[0]);
            ymin = ymin.min(p[1]);
            ymax = ymax.max(p[1]);
        }
        let clampx = |v: f64| v.clamp(0.0, f64::from(w)) as usize;
        let clampy = |v: f64| v.clamp(0.0, f64::from(h)) as usize;
        self.acc.reset([
            clampx(xmin.floor()),
            clampy(ymin.floor()),
            clampx(xmax.ceil() + 1.0),
            clampy(ymax.ceil() + 1.0),
        ]);
    }

    /// Adds a polygon's anti-aliased coverage to the current object (scanline fill, even-odd).
    fn add_polygon(&mut self, pts: &[[f64; 2]], grey: f64) {
        let acc = &mut self.acc;
        if acc.w == 0 || acc.h == 0 || pts.len() < 3 {
            return;
        }
        let n = pts.len();
        let (mut ymin, mut ymax) = (f64::MAX, f64::MIN);
        for p in pts {
            ymin = ymin.min(p[1]);
            ymax = ymax.max(p[1]);
        }
        let row0 = (ymin.floor().max(acc.y0 as f64)) as usize;
        let row1 = (ymax.ceil().min((acc.y0 + acc.h) as f64)).max(0.0) as usize;
        let weight = 1.0 / SUBSAMPLES as f64;
        let xlo = acc.x0 as f64;
        let xhi = (acc.x0 + acc.w) as f64;
        let mut xs: [f64; 64] = [0.0; 64];
        for row in row0..row1 {
            for s in 0..SUBSAMPLES {
                let y = row as f64 + (s as f64 + 0.5) * weight;
                let mut m = 0;
                for i in 0..n {
                    let a = pts[i];
                    let b = pts[(i + 1) % n];
                    if (a[1] <= y) != (b[1] <= y) && m < xs.len() {
                        xs[m] = a[0] + (y - a[1]) * (b[0] - a[0]) / (b[1] - a[1]);
                        m += 1;
                    }
                }
                let xs = &mut xs[..m];
                xs.sort_by(f64::total_cmp);
                let base = (row - acc.y0) * acc.w;
                for span in xs.chunks_exact(2) {
                    let xa = span[0].clamp(xlo, xhi);
                    let xb = span[1].clamp(xlo, xhi);
                    if xb <= xa {
                        continue;
                    }
                    let ia = xa.floor() as usize;
                    let ib = (xb.ceil() as usize).min(acc.x0 + acc.w);
                    for px in ia..ib {
                        let left = xa.max(px as f64);
                        let right = xb.min(px as f64 + 1.0);
                        let c = ((right - left).max(0.0) * weight) as f32;
                        let k = base + px - acc.x0;
                        acc.cov[k] += c;
                        acc.col[k] += c * grey as f32;
                    }
                }
            }
        }
    }

    /// Composites the current object over the image.
    fn composite(&mut self) {
        let [w, _] = self.model.resolution;
        let acc = &self.acc;
        for r in 0..acc.h {
            let img_row = (acc.y0 + r) * w as usize + acc.x0;
            for c in 0..acc.w {
                let k = r * acc.w + c;
                let cov = acc.cov[k].min(1.0);
                if cov > 0.0 {
                    let col = acc.col[k] / acc.cov[k].max(1.0);
                    let px = &mut self.image[img_row + c];
                    *px = *px * (1.0 - cov) + col;
                }
            }
        }
    }

    /// Lighting falloff, blur, noise.
    fn post_process(&mut self) {
        let [w, h] = self.model.resolution;
        let (wu, hu) = (w as usize, h as usize);
        let g = self.spec.lighting_gradient;
        if g > 0.0 {
            // Brightest at the left edge, `1 - g` at the right edge.
            for (i, px) in self.image.iter_mut().enumerate() {
                let u = (i % wu) as f64 + 0.5;
                *px *= (1.0 - g * u / f64::from(w)) as f32;
            }
        }
        if self.spec.blur_px > 0.0 {
            let sigma = self.spec.blur_px;
            let radius = (3.0 * sigma).ceil() as usize;
            let mut kernel: Vec<f32> = (0..=2 * radius)
                .map(|i| {
                    let d = i as f64 - radius as f64;
                    (-(d * d) / (2.0 * sigma * sigma)).exp() as f32
                })
                .collect();
            let sum: f32 = kernel.iter().sum();
            kernel.iter_mut().for_each(|k| *k /= sum);
            self.tmp.clear();
            self.tmp.resize(wu * hu, 0.0);
            // Horizontal then vertical, clamping at the borders.
            for y in 0..hu {
                for x in 0..wu {
                    let mut s = 0.0;
                    for (i, k) in kernel.iter().enumerate() {
                        let xx = (x + i).saturating_sub(radius).min(wu - 1);
                        s += k * self.image[y * wu + xx];
                    }
                    self.tmp[y * wu + x] = s;
                }
            }
            for y in 0..hu {
                for x in 0..wu {
                    let mut s = 0.0;
                    for (i, k) in kernel.iter().enumerate() {
                        let yy = (y + i).saturating_sub(radius).min(hu - 1);
                        s += k * self.tmp[yy * wu + x];
                    }
                    self.image[y * wu + x] = s;
                }
            }
        }
        if self.spec.noise_std > 0.0 {
            let mut noise = Noise::new(
                self.seed
                    .wrapping_mul(0x2545_F491_4F6C_DD1D)
                    .wrapping_add(self.frame_index),
            );
            let s = self.spec.noise_std as f32;
            for px in &mut self.image {
                *px += s * noise.normal();
            }
        }
    }
}

/// The simulated camera behind [`slp_hal::Camera`]: renders the newest [`Scene`] it was handed.
///
/// Hand it snapshots with [`SimCamera::set_scene`] from whichever thread owns the `Sim`
/// (`Scene::from_sim`); the camera keeps no reference into the world and takes no lock.
#[derive(Debug, Clone)]
pub struct SimCamera {
    renderer: Renderer,
    scene: Option<Scene>,
}

impl SimCamera {
    /// A camera rendering with `renderer`.
    #[must_use]
    pub fn new(renderer: Renderer) -> Self {
        Self {
            renderer,
            scene: None,
        }
    }

    /// The camera of `scenario` (its `[camera]`, `[table]` and seed).
    ///
    /// # Errors
    /// As [`Renderer::new`].
    pub fn for_scenario(scenario: &Scenario) -> Result<Self, SimCameraError> {
        Ok(Self::new(Renderer::new(
            &scenario.camera,
            &scenario.table,
            scenario.seed,
        )?))
    }

    /// Replaces the snapshot the next [`Camera::capture`] renders.
    pub fn set_scene(&mut self, scene: Scene) {
        self.scene = Some(scene);
    }

    /// The camera geometry (truth, for tests and reports).
    #[must_use]
    pub fn model(&self) -> &CameraModel {
        self.renderer.model()
    }
}

impl Camera for SimCamera {
    type Error = SimCameraError;

    fn info(&self) -> CameraInfo {
        self.renderer.info()
    }

    /// Renders the snapshot held, stamped with its time.
    ///
    /// # Errors
    /// [`SimCameraError::NoScene`] before the first [`SimCamera::set_scene`].
    fn capture(&mut self, frame: &mut GrayFrame) -> Result<(), Self::Error> {
        let scene = self.scene.as_ref().ok_or(SimCameraError::NoScene)?;
        self.renderer.render(scene, frame);
        Ok(())
    }

    /// Renders the snapshot held if it was taken at or after `not_before_ns`. Never waits:
    /// nothing newer can be handed to the camera during the call, so an older snapshot is a
    /// timeout at once.
    ///
    /// # Errors
    /// [`SimCameraError::NoScene`] before the first snapshot; [`SimCameraError::Stale`] (kind
    /// `Timeout`) when the snapshot is older than asked.
    fn capture_after(
        &mut self,
        not_before_ns: TimestampNs,
        _timeout: Duration,
        frame: &mut GrayFrame,
    ) -> Result<(), Self::Error> {
        let scene = self.scene.as_ref().ok_or(SimCameraError::NoScene)?;
        if scene.stamp_ns < not_before_ns {
            return Err(SimCameraError::Stale {
                not_before_ns,
                scene_ns: scene.stamp_ns,
            });
        }
        self.renderer.render(scene, frame);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn one_box(pose: PlanarPose) -> Scene {
        Scene {
            boxes: vec![SceneBox {
                pose,
                size_m: [0.10, 0.06, 0.05],
                base_z_m: 0.0,
            }],
            pusher: None,
            stamp_ns: 0,
        }
    }

    fn renderer(spec: CameraSpec) -> Renderer {
        let s = Scenario::builtin("one-box").unwrap();
        Renderer::new(&spec, &s.table, 5).unwrap()
    }

    #[test]
    fn projection_matrix_agrees_with_project() {
        let r = renderer(CameraSpec {
            tilt_deg: 7.0,
            ..CameraSpec::default()
        });
        let p = r.model().projection_matrix();
        for q in [
            Vector3::new(0.3, 0.2, 0.0),
            Vector3::new(0.6, -0.3, 0.05),
            Vector3::new(0.45, 0.0, 0.2),
        ] {
            let a = r.model().project(&q).unwrap();
            let h = p * q.push(1.0);
            assert!((h.x / h.z - a[0]).abs() < 1e-9 && (h.y / h.z - a[1]).abs() < 1e-9);
        }
    }

    #[test]
    fn axes_and_centre() {
        let r = renderer(CameraSpec::default());
        let m = r.model();
        let c = m.project(&Vector3::new(0.45, 0.0, 0.0)).unwrap();
        assert!((c[0] - 320.0).abs() < 1e-9 && (c[1] - 240.0).abs() < 1e-9);
        // +x world is image up, +y world is image left.
        let px = m.project(&Vector3::new(0.55, 0.0, 0.0)).unwrap();
        let py = m.project(&Vector3::new(0.45, 0.1, 0.0)).unwrap();
        assert!(px[1] < 240.0 && (px[0] - 320.0).abs() < 1e-9);
        assert!(py[0] < 320.0 && (py[1] - 240.0).abs() < 1e-9);
    }

    #[test]
    fn box_area_matches_projection_and_sides_show_off_axis() {
        let mut r = renderer(CameraSpec::default());
        let mut f = GrayFrame::default();
        r.render(&one_box(PlanarPose::new(0.45, 0.0, 0.0)), &mut f);
        // Top face 0.10 x 0.06 at 1.15 m: (f * 0.1 / 1.15) * (f * 0.06 / 1.15) pixels.
        let fpx = r.model().focal_px;
        let expect = (fpx * 0.10 / 1.15) * (fpx * 0.06 / 1.15);
        let bright: f64 = f
            .pixels
            .iter()
            .map(|&p| ((f64::from(p) - TABLE_GREY) / (BOX_TOP_GREY - TABLE_GREY)).clamp(0.0, 1.0))
            .sum();
        assert!(
            (bright - expect).abs() / expect < 0.01,
            "{bright} vs {expect}"
        );
        // Off axis, some side-face grey appears.
        r.render(&one_box(PlanarPose::new(0.30, 0.2, 0.4)), &mut f);
        let side = f
            .pixels
            .iter()
            .filter(|&&p| (f64::from(p) - SIDE_GREY_MID).abs() <= SIDE_GREY_SPREAD + 1.0)
            .count();
        assert!(side > 50, "{side} side pixels");
    }

    #[test]
    fn deterministic_noise_and_pusher_marker() {
        let spec = CameraSpec {
            noise_std: 3.0,
            blur_px: 0.7,
            lighting_gradient: 0.1,
            ..CameraSpec::default()
        };
        let mut scene = one_box(PlanarPose::new(0.4, 0.1, 0.2));
        scene.pusher = Some(ScenePusher {
            center_m: Vector3::new(0.5, -0.1, 0.02),
            radius_m: 0.015,
        });
        let (mut a, mut b) = (GrayFrame::default(), GrayFrame::default());
        renderer(spec).render(&scene, &mut a);
        renderer(spec).render(&scene, &mut b);
        assert_eq!(a, b);
        let r = renderer(spec);
        let m = r.model().project(&Vector3::new(0.5, -0.1, 0.02)).unwrap();
        let idx = m[1] as usize * 640 + m[0] as usize;
        assert!(a.pixels[idx] > 230, "marker grey {}", a.pixels[idx]);
        // Two frames of one renderer differ only by noise.
        let mut r = renderer(spec);
        r.render(&scene, &mut a);
        r.render(&scene, &mut b);
        assert_ne!(a, b);
    }

    #[test]
    fn noise_has_the_asked_spread() {
        let mut n = Noise::new(3);
        let k = 200_000;
        let v: Vec<f64> = (0..k).map(|_| f64::from(n.normal())).collect();
        let mean = v.iter().sum::<f64>() / f64::from(k);
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / f64::from(k);
        assert!(
            mean.abs() < 0.01 && (var - 1.0).abs() < 0.01,
            "{mean} {var}"
        );
    }

    #[test]
    fn camera_trait_needs_a_scene() {
        let s = Scenario::builtin("three-boxes").unwrap();
        let mut cam = SimCamera::for_scenario(&s).unwrap();
        let mut f = GrayFrame::default();
        assert_eq!(cam.capture(&mut f), Err(SimCameraError::NoScene));
        cam.set_scene(one_box(PlanarPose::new(0.45, 0.0, 0.0)));
        cam.capture(&mut f).unwrap();
        assert_eq!(cam.info().width_px, 640);
        assert_eq!(f.pixels.len(), 640 * 480);
    }
}
