//! Hinges between boxes (paper section III-C, "Identifying joints between objects"): revolute
//! joints about the vertical axis, found from the boxes' observed planar poses alone.
//!
//! For every unordered pair of boxes the detector keeps the relative pose of `b` in `a`'s body
//! axes, `r = R(-theta_a) (p_b - p_a)` and `phi = theta_b - theta_a`, in every frame where both
//! are seen, and decides between three models of that relative pose, in the manner of the
//! articulation-model literature (Sturm, Stachniss, Burgard, JAIR 2011):
//!
//! - rigid: the relative pose is constant (3 parameters). It also covers two boxes that never
//!   moved with respect to each other, glued or not;
//! - revolute: a point `c_a` fixed in `a`'s axes and a point `c_b` fixed in `b`'s axes stay
//!   together, `r_k = c_a - R(phi_k) c_b` (4 parameters and one hinge angle per frame). This is
//!   linear in `(c_a, c_b)`: one 4 x 4 least-squares solve over all frames, from running sums;
//! - free: any relative pose (3 parameters per frame).
//!
//! Each model is scored by `chi^2 + k ln n` (BIC, `n` = 3 numbers per frame) with the noise of
//! [`HingeConfig`], and the posterior of the revolute model is the hinge's confidence.
//!
//! Two relative poses are always related by a rotation about some point (the paper's centre,
//! step 3), so one relative rotation, however large, says nothing about a hinge: a box pushed
//! alone beside a static one turns about wherever the pusher turned it. The *spread test*
//! therefore asks for at least [`HingeConfig::min_distinct_angles`] (3) relative angles that are
//! pairwise farther apart than the rotation threshold before either rule may declare a joint, and
//! the anchor must lie within [`HingeConfig::max_anchor_range_m`] of both box centres. Relative
//! translation without rotation (impossible at a hinge) is evidence the model comparison uses and
//! the paper's rule ignores.
//!
//! The paper's rule (steps 1-5, with the relative form of step 3: the paper mixes world and body
//! vectors) is computed beside it: a centre per frame change with enough relative rotation, and a
//! joint where the variance of the centres' x plus y is below a threshold.
//!
//! Box headings must be continuous between frames (as [`crate::track::Tracker`] makes them): a
//! heading flipped by the rectangle's symmetry looks like a relative rotation of pi.
//!
//! ```
//! use slp_hal::PlanarPose;
//! use slp_perception::hinge::{HingeConfig, HingeDetector};
//!
//! // Box 1 hinged to box 0 at (0.04, 0) in box 0's axes and (-0.045, 0) in its own.
//! let (c_a, c_b) = ([0.04, 0.0], [-0.045, 0.0]);
//! let mut det = HingeDetector::new(2, HingeConfig::default());
//! for (k, (th_a, phi)) in [(0.0, 0.0), (0.3, 0.35), (0.1, -0.3), (0.5, 0.6)].into_iter().enumerate() {
//!     let a = PlanarPose::new(0.3 + 0.02 * k as f64, 0.1, th_a);
//!     let w = a.transform_point(c_a);
//!     let th_b: f64 = th_a + phi;
//!     let (s, c) = th_b.sin_cos();
//!     let b = PlanarPose::new(w[0] - (c * c_b[0] - s * c_b[1]), w[1] - (s * c_b[0] + c * c_b[1]), th_b);
//!     det.update(k as u64, &[Some(a), Some(b)]);
//! }
//! let hinges = det.hinges();
//! assert_eq!(hinges.len(), 1);
//! assert!((hinges[0].anchor_in_boxes[0][0] - 0.04).abs() < 1e-6);
//! ```

use serde::Serialize;
use slp_hal::math::wrap_angle;
use slp_hal::{PlanarPose, TimestampNs};

/// At most this many distinct relative angles are remembered per pair (the spread test needs 3).
const MAX_ANGLE_CLUSTERS: usize = 8;

/// Settings of [`HingeDetector`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HingeConfig {
    /// Standard deviation of an observed box centre, per axis, metres. Default 0.001.
    pub position_sigma_m: f64,
    /// Standard deviation of an observed box heading, radians. Default 0.5 degrees.
    pub angle_sigma_rad: f64,
    /// A change of relative angle smaller than this many of its standard deviations (two angle
    /// sigmas: four headings enter it) gives no centre, and two relative angles closer than it
    /// are not distinct for the spread test. Default 3 (3 degrees with the default sigma).
    pub min_rotation_sigmas: f64,
    /// Both rules need at least this many distinct relative angles (the spread test). Default 3;
    /// values below 3 are taken as 3 (two poses always fit a hinge).
    pub min_distinct_angles: usize,
    /// A hinge's anchor is at most this far from each box's centre, metres. Default 0.10.
    pub max_anchor_range_m: f64,
    /// For boxes whose size is known ([`HingeDetector::set_box_size`]), the anchor is at most
    /// this far outside one of the two footprints, metres (a scenario's anchor lies inside one
    /// of them; the other box hangs on the link). Default 0.015.
    pub max_anchor_gap_m: f64,
    /// The model comparison declares a hinge only when the anchor's standard deviation (per axis,
    /// from the fit) is at most this, metres: until then the hinge is not yet known. Default 0.004.
    pub max_anchor_sigma_m: f64,
    /// The model comparison declares a hinge only from at least this many frames with both boxes
    /// seen. Default 4 (three frame changes): from 3 frames the revolute model keeps only two
    /// redundant numbers, and a box turned twice beside a static one passes it one time in 15.
    pub min_frames: usize,
    /// The model comparison declares a hinge when the revolute model is the most probable and its
    /// posterior is at least this. Default 0.5.
    pub min_confidence: f64,
    /// The paper's rule: a joint when the variance of the centres' x plus y is below this,
    /// square metres. Default 4e-4 (an RMS spread of 2 cm).
    pub paper_variance_m2: f64,
    /// The paper's rule needs at least this many centres. Default 2.
    pub paper_min_centres: usize,
    /// The paper's rule takes a centre from every pair of frames (i, f), not only consecutive
    /// ones. Costs O(frames) per pair and update and keeps every relative pose. Default false.
    pub all_frame_pairs: bool,
}

impl Default for HingeConfig {
    fn default() -> Self {
        Self {
            position_sigma_m: 0.001,
            angle_sigma_rad: 0.5_f64.to_radians(),
            min_rotation_sigmas: 3.0,
            min_distinct_angles: 3,
            max_anchor_range_m: 0.10,
            max_anchor_gap_m: 0.015,
            max_anchor_sigma_m: 0.004,
            min_frames: 4,
            min_confidence: 0.5,
            paper_variance_m2: 4e-4,
            paper_min_centres: 2,
            all_frame_pairs: false,
        }
    }
}

impl HingeConfig {
    /// The smallest change of relative angle that gives a centre, radians.
    #[must_use]
    pub fn min_rotation_rad(&self) -> f64 {
        self.min_rotation_sigmas * 2.0 * self.angle_sigma_rad
    }
}

/// One observed configuration: a stamp and each box's pose by id (`None`: not seen).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Configuration {
    /// When the frame was taken.
    pub stamp_ns: TimestampNs,
    /// Pose of box `id` at index `id`, world frame.
    pub poses: Vec<Option<PlanarPose>>,
}

/// The three models of a pair's relative motion.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum JointModel {
    /// Constant relative pose.
    Rigid,
    /// Rotation about a point fixed in both boxes.
    Revolute,
    /// Anything else.
    Free,
}

/// The model comparison for one ordered pair `(a, b)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PairModel {
    /// `[a, b]`: anchors below are in `a`'s axes first.
    pub boxes: [usize; 2],
    /// Frames in which both boxes were seen.
    pub frames: usize,
    /// Distinct relative angles seen (capped at 8): the spread test.
    pub distinct_angles: usize,
    /// BIC of rigid, revolute, free (`chi^2 + k ln n`; infinite where a model cannot be fitted).
    pub bic: [f64; 3],
    /// Posterior probabilities of rigid, revolute, free.
    pub posterior: [f64; 3],
    /// The most probable model.
    pub best: JointModel,
    /// The revolute model's anchor, `[in a's axes, in b's axes]`, metres; `None` when the
    /// relative angle never changed enough to fit it.
    pub anchor_in_boxes: Option<[[f64; 2]; 2]>,
    /// Standard deviation of the anchor per axis from the fit, metres (the same in both boxes'
    /// axes; NaN without an anchor).
    pub anchor_sigma_m: f64,
    /// RMS distance between the anchor as carried by `a` and by `b`, metres (NaN without one).
    pub rms_residual_m: f64,
    /// The revolute model won with at least the configured confidence, from enough frames, the
    /// spread test passed, the anchor is known to the configured sigma and lies within range of
    /// both boxes (and within the gap of one of their footprints where their sizes are known).
    pub hinge: bool,
}

/// A detected hinge, as a run reports it (`hinges_detected` in the scenario format).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DetectedHinge {
    /// The two boxes, `a < b`.
    pub boxes: [usize; 2],
    /// The anchor in world x, y at the last frame where both were seen, metres (the mean of the
    /// anchor as carried by each box).
    pub anchor: [f64; 2],
    /// The anchor `[x, y]` in `a`'s axes and `[x, y]` in `b`'s axes, metres.
    pub anchor_in_boxes: [[f64; 2]; 2],
    /// Posterior of the revolute model among rigid, revolute and free, in `[0, 1]`.
    pub confidence: f64,
}

/// The paper's rule for one ordered pair `(a, b)`: centres of the relative rotation in `a`'s axes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PaperJoint {
    /// `[a, b]`: the centres are in `a`'s axes.
    pub boxes: [usize; 2],
    /// Centres found (frame changes with enough relative rotation).
    pub centres: usize,
    /// Frame changes with too little relative rotation to give a centre.
    pub small_rotations: usize,
    /// Mean centre in `a`'s axes, metres (NaN without centres).
    pub mean_m: [f64; 2],
    /// Variance of the centres' x plus y, square metres (NaN with fewer than two).
    pub variance_m2: f64,
    /// A joint: enough centres, the variance below the threshold and the spread test passed, in
    /// both orders `(a, b)` and `(b, a)` (so the two entries of the matrix agree).
    pub joint: bool,
}

/// The paper's model of the system: per ordered pair `(a, b)` the anchor in `a`'s axes, NaN
/// where there is none (and on the diagonal). Row major: entry `a * n + b`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HingeMatrix {
    /// Number of boxes.
    pub n: usize,
    /// Anchor x in the row box's axes, metres.
    pub x_m: Vec<f64>,
    /// Anchor y in the row box's axes, metres.
    pub y_m: Vec<f64>,
}

impl HingeMatrix {
    fn empty(n: usize) -> Self {
        Self {
            n,
            x_m: vec![f64::NAN; n * n],
            y_m: vec![f64::NAN; n * n],
        }
    }

    fn set(&mut self, a: usize, b: usize, p: [f64; 2]) {
        self.x_m[a * self.n + b] = p[0];
        self.y_m[a * self.n + b] = p[1];
    }

    /// The anchor of `(a, b)` in `a`'s axes, or `None` (no joint, or an index out of range).
    #[must_use]
    pub fn get(&self, a: usize, b: usize) -> Option<[f64; 2]> {
        if a >= self.n || b >= self.n {
            return None;
        }
        let p = [self.x_m[a * self.n + b], self.y_m[a * self.n + b]];
        (p[0].is_finite() && p[1].is_finite()).then_some(p)
    }
}

/// What one [`HingeDetector::update`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct UpdateReport {
    /// The frame was used (its stamp is later than the last used frame's).
    pub accepted: bool,
    /// Boxes with a finite pose.
    pub seen: usize,
    /// Poses with a NaN or infinite component, treated as unseen.
    pub non_finite: usize,
    /// Poses beyond the detector's number of boxes, ignored.
    pub extra: usize,
}

/// A relative pose of `b` in `a`'s axes.
#[derive(Debug, Clone, Copy, PartialEq)]
struct RelPose {
    r: [f64; 2],
    phi: f64,
}

/// Running mean and squared deviations of 2D points (Welford).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Moments {
    n: usize,
    mean: [f64; 2],
    m2: [f64; 2],
}

impl Moments {
    fn push(&mut self, p: [f64; 2]) {
        self.n += 1;
        let n = self.n as f64;
        for ((x, mean), m2) in p.into_iter().zip(&mut self.mean).zip(&mut self.m2) {
            let d = x - *mean;
            *mean += d / n;
            *m2 += d * (x - *mean);
        }
    }

    fn variance(&self) -> f64 {
        if self.n < 2 {
            f64::NAN
        } else {
            (self.m2[0] + self.m2[1]) / self.n as f64
        }
    }
}

/// Everything kept for one unordered pair `a < b`, relative poses of `b` in `a`'s axes.
#[derive(Debug, Clone, PartialEq, Default)]
struct PairState {
    /// Frames with both seen.
    k: usize,
    /// The first relative position: sums are of `r - r0`, against cancellation.
    r0: [f64; 2],
    sum_r: [f64; 2],
    /// Sum of `r r^T`: xx, xy, yy.
    sum_rr: [f64; 3],
    sum_r2: f64,
    sum_cos: f64,
    sum_sin: f64,
    /// Sum of `R(phi)^T r`.
    sum_rtr: [f64; 2],
    clusters: Vec<f64>,
    last: Option<RelPose>,
    last_poses: Option<(PlanarPose, PlanarPose)>,
    history: Vec<RelPose>,
    /// Paper's centres in `a`'s axes and in `b`'s axes.
    centres_a: Moments,
    centres_b: Moments,
    small_rotations: usize,
}

impl PairState {
    fn push(&mut self, pa: PlanarPose, pb: PlanarPose, cfg: &HingeConfig) {
        let rel = RelPose {
            r: pa.inverse_transform_point([pb.x_m, pb.y_m]),
            phi: wrap_angle(pb.theta_rad - pa.theta_rad),
        };
        if self.k == 0 {
            self.r0 = rel.r;
        }
        self.k += 1;
        let r = [rel.r[0] - self.r0[0], rel.r[1] - self.r0[1]];
        let (s, c) = rel.phi.sin_cos();
        self.sum_r[0] += r[0];
        self.sum_r[1] += r[1];
        self.sum_rr[0] += r[0] * r[0];
        self.sum_rr[1] += r[0] * r[1];
        self.sum_rr[2] += r[1] * r[1];
        self.sum_r2 += r[0] * r[0] + r[1] * r[1];
        self.sum_cos += c;
        self.sum_sin += s;
        self.sum_rtr[0] += c * r[0] + s * r[1];
        self.sum_rtr[1] += -s * r[0] + c * r[1];

        let min_rot = cfg.min_rotation_rad();
        if self.clusters.len() < MAX_ANGLE_CLUSTERS
            && self
                .clusters
                .iter()
                .all(|&q| wrap_angle(rel.phi - q).abs() > min_rot)
        {
            self.clusters.push(rel.phi);
        }

        // Step 3 and 4 of the paper: a centre per frame change (i, f).
        if cfg.all_frame_pairs {
            let hist = std::mem::take(&mut self.history);
            for &ri in &hist {
                self.push_centre(ri, rel, min_rot);
            }
            self.history = hist;
            self.history.push(rel);
        } else if let Some(ri) = self.last {
            self.push_centre(ri, rel, min_rot);
        }
        self.last = Some(rel);
        self.last_poses = Some((pa, pb));
    }

    fn push_centre(&mut self, ri: RelPose, rf: RelPose, min_rot: f64) {
        match rotation_centre(ri.r, ri.phi, rf.r, rf.phi, min_rot) {
            Some(c_a) => {
                // The same point in b's axes (it is fixed in both during the relative rotation).
                let (s, c) = rf.phi.sin_cos();
                let d = [c_a[0] - rf.r[0], c_a[1] - rf.r[1]];
                let c_b = [c * d[0] + s * d[1], -s * d[0] + c * d[1]];
                self.centres_a.push(c_a);
                self.centres_b.push(c_b);
            }
            None => self.small_rotations += 1,
        }
    }

    /// The revolute fit: `(c_a, c_b, ssr)` or `None` when the angles do not determine it.
    fn revolute_fit(&self) -> Option<([f64; 2], [f64; 2], f64, f64)> {
        let k = self.k as f64;
        let s2 = self.sum_cos * self.sum_cos + self.sum_sin * self.sum_sin;
        // Schur complement of the normal equations (K I, -S; -S^T, K I): D I, D = K - |S|^2 / K.
        let d = k - s2 / k;
        if self.k < 2 || d.is_nan() || d <= 1e-9 * k {
            return None;
        }
        let (cs, sn) = (self.sum_cos, self.sum_sin);
        let rho = self.sum_r;
        let q = self.sum_rtr;
        // S^T rho with S = [[cs, -sn], [sn, cs]].
        let st_rho = [cs * rho[0] + sn * rho[1], -sn * rho[0] + cs * rho[1]];
        let v = [(st_rho[0] / k - q[0]) / d, (st_rho[1] / k - q[1]) / d];
        let sv = [cs * v[0] - sn * v[1], sn * v[0] + cs * v[1]];
        let u = [(rho[0] + sv[0]) / k, (rho[1] + sv[1]) / k];
        let dot = |x: [f64; 2], y: [f64; 2]| x[0] * y[0] + x[1] * y[1];
        let ssr = (self.sum_r2 + k * dot(u, u) + k * dot(v, v) - 2.0 * dot(u, rho)
            + 2.0 * dot(v, q)
            - 2.0 * dot(u, sv))
        .max(0.0);
        let c_a = [u[0] + self.r0[0], u[1] + self.r0[1]];
        Some((c_a, v, ssr, d))
    }

    fn model(
        &self,
        a: usize,
        b: usize,
        cfg: &HingeConfig,
        sizes: [Option<[f64; 2]>; 2],
    ) -> Option<PairModel> {
        if self.k < 2 {
            return None;
        }
        let k = self.k as f64;
        let ln_n = (3.0 * k).ln();
        let sp2 = cfg.position_sigma_m * cfg.position_sigma_m;
        let st2 = cfg.angle_sigma_rad * cfg.angle_sigma_rad;

        // Rigid: scatter of r about its mean, with the covariance of r in a's axes
        // (2 sp^2 I from the centres, st^2 along perp(r) from a's heading).
        let mean = [self.sum_r[0] / k, self.sum_r[1] / k];
        let m = [
            self.sum_rr[0] - k * mean[0] * mean[0],
            self.sum_rr[1] - k * mean[0] * mean[1],
            self.sum_rr[2] - k * mean[1] * mean[1],
        ];
        let rbar = [mean[0] + self.r0[0], mean[1] + self.r0[1]];
        let w = [-rbar[1], rbar[0]];
        let w2 = w[0] * w[0] + w[1] * w[1];
        let wmw = w[0] * w[0] * m[0] + 2.0 * w[0] * w[1] * m[1] + w[1] * w[1] * m[2];
        let a2 = 2.0 * sp2;
        let chi_pos = ((m[0] + m[2]) - st2 * wmw / (a2 + st2 * w2)) / a2;
        // Chord form of the angular scatter: sum 2 (1 - cos(phi_k - mean)) = 2K - 2|S|.
        let resultant = self.sum_cos.hypot(self.sum_sin);
        let chi_phi = (2.0 * k - 2.0 * resultant).max(0.0) / (2.0 * st2);
        let bic_rigid = chi_pos.max(0.0) + chi_phi + 3.0 * ln_n;

        let fit = self.revolute_fit();
        let mut anchor = None;
        let mut anchor_sigma = f64::NAN;
        let mut rms = f64::NAN;
        let mut bic_rev = f64::INFINITY;
        if let Some((c_a, c_b, ssr, d)) = fit {
            let n2 = |p: [f64; 2]| p[0] * p[0] + p[1] * p[1];
            let se2 = 2.0 * sp2 + (n2(c_a) + n2(c_b)) * st2;
            let chi = ssr / se2;
            if chi.is_finite() && c_a.iter().chain(&c_b).all(|x| x.is_finite()) {
                bic_rev = chi + (k + 4.0) * ln_n;
                anchor = Some([c_a, c_b]);
                // Both diagonal blocks of the inverse normal matrix are I / D.
                anchor_sigma = (se2 / d).sqrt();
                rms = (ssr / k).sqrt();
            }
        }
        let bic_free = 3.0 * k * ln_n;
        let bic = [bic_rigid, bic_rev, bic_free];
        let best_bic = bic.iter().copied().fold(f64::INFINITY, f64::min);
        let mut posterior = bic.map(|x| (-(x - best_bic) / 2.0).exp());
        let total: f64 = posterior.iter().sum();
        if !(total.is_finite() && total > 0.0) {
            return None;
        }
        for p in &mut posterior {
            *p /= total;
        }
        let best = if posterior[1] >= posterior[0] && posterior[1] >= posterior[2] {
            JointModel::Revolute
        } else if posterior[0] >= posterior[2] {
            JointModel::Rigid
        } else {
            JointModel::Free
        };
        let spread_ok = self.clusters.len() >= cfg.min_distinct_angles.max(3);
        let in_reach = |c: [f64; 2]| c[0].hypot(c[1]) <= cfg.max_anchor_range_m;
        // Without a known size a footprint does not rule the anchor out.
        let on_footprint = |c: [f64; 2], size: Option<[f64; 2]>| {
            size.is_none_or(|s| {
                let gx = (c[0].abs() - s[0] / 2.0).max(0.0);
                let gy = (c[1].abs() - s[1] / 2.0).max(0.0);
                gx.hypot(gy) <= cfg.max_anchor_gap_m
            })
        };
        // The axis lies on (or next to) one of the two boxes, the link reaching to the other.
        let in_range = anchor.is_some_and(|[c_a, c_b]| {
            in_reach(c_a)
                && in_reach(c_b)
                && (on_footprint(c_a, sizes[0]) || on_footprint(c_b, sizes[1]))
        });
        let hinge = best == JointModel::Revolute
            && posterior[1] >= cfg.min_confidence
            && self.k >= cfg.min_frames
            && spread_ok
            && anchor_sigma <= cfg.max_anchor_sigma_m
            && in_range;
        let model = PairModel {
            boxes: [a, b],
            frames: self.k,
            distinct_angles: self.clusters.len(),
            bic,
            posterior,
            best,
            anchor_in_boxes: anchor,
            anchor_sigma_m: anchor_sigma,
            rms_residual_m: rms,
            hinge,
        };
        Some(model)
    }
}

/// Finds hinges between `n` boxes from their observed poses, frame by frame.
///
/// # Real-time
/// [`update`](Self::update) costs O(n^2) (one constant-time step per pair) and allocates only
/// when a pair sees a new distinct relative angle (at most 8 times per pair), or with
/// [`HingeConfig::all_frame_pairs`], where it is O(n^2 frames) and keeps every relative pose.
/// The queries allocate their results and cost O(n^2).
#[derive(Debug, Clone)]
pub struct HingeDetector {
    n: usize,
    config: HingeConfig,
    /// Unordered pairs `a < b`, index `pair_index(a, b)`.
    pairs: Vec<PairState>,
    frames: usize,
    last_stamp: Option<TimestampNs>,
    non_finite: usize,
    stale: usize,
    scratch: Vec<Option<PlanarPose>>,
    sizes: Vec<Option<[f64; 2]>>,
}

impl HingeDetector {
    /// A detector for boxes `0..n_boxes`.
    #[must_use]
    pub fn new(n_boxes: usize, config: HingeConfig) -> Self {
        Self {
            n: n_boxes,
            config,
            pairs: vec![PairState::default(); n_boxes * n_boxes.saturating_sub(1) / 2],
            frames: 0,
            last_stamp: None,
            non_finite: 0,
            stale: 0,
            scratch: Vec::with_capacity(n_boxes),
            sizes: vec![None; n_boxes],
        }
    }

    /// Tells the detector box `id`'s footprint, `[length, width]` in metres along its body x
    /// and y (the length axis is the heading, as [`slp_hal::BoxFootprint`] has it): a hinge's anchor
    /// must then lie within [`HingeConfig::max_anchor_gap_m`] of it or of its partner's. Ignored for an id out of
    /// range or sizes that are not positive and finite.
    pub fn set_box_size(&mut self, id: usize, size_m: [f64; 2]) {
        if let Some(s) = self.sizes.get_mut(id)
            && size_m.iter().all(|x| x.is_finite() && *x > 0.0)
        {
            *s = Some(size_m);
        }
    }

    /// The settings.
    #[must_use]
    pub fn config(&self) -> &HingeConfig {
        &self.config
    }

    /// Number of boxes.
    #[must_use]
    pub fn n_boxes(&self) -> usize {
        self.n
    }

    /// Frames used so far.
    #[must_use]
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// Poses skipped so far because a component was NaN or infinite.
    #[must_use]
    pub fn skipped_non_finite(&self) -> usize {
        self.non_finite
    }

    /// Frames skipped so far because their stamp was not later than the last used one.
    #[must_use]
    pub fn skipped_stale(&self) -> usize {
        self.stale
    }

    fn pair_index(&self, a: usize, b: usize) -> usize {
        // Row a of the strict upper triangle starts after sum_{i<a} (n - 1 - i) entries.
        a * (2 * self.n - a - 1) / 2 + (b - a - 1)
    }

    /// Adds one observed configuration: `poses[id]` is box `id`'s world pose or `None` when it
    /// was not seen. Poses with a non-finite component count as unseen (and are counted), poses
    /// beyond `n_boxes` are ignored, and a frame whose stamp is not later than the last used
    /// frame's is skipped (the same camera frame twice would count its noise twice).
    ///
    /// # Frames
    /// World poses in; everything kept is relative (in the boxes' body axes).
    pub fn update(&mut self, stamp_ns: TimestampNs, poses: &[Option<PlanarPose>]) -> UpdateReport {
        let mut report = UpdateReport {
            extra: poses.len().saturating_sub(self.n),
            ..UpdateReport::default()
        };
        if self.last_stamp.is_some_and(|s| stamp_ns <= s) {
            self.stale += 1;
            return report;
        }
        report.accepted = true;
        self.last_stamp = Some(stamp_ns);
        self.frames += 1;
        self.scratch.clear();
        for id in 0..self.n {
            let p = poses.get(id).copied().flatten();
            let p = match p {
                Some(p) if p.is_finite() => {
                    report.seen += 1;
                    Some(p)
                }
                Some(_) => {
                    report.non_finite += 1;
                    None
                }
                None => None,
            };
            self.scratch.push(p);
        }
        self.non_finite += report.non_finite;
        for a in 0..self.n {
            let Some(pa) = self.scratch[a] else { continue };
            for b in a + 1..self.n {
                let Some(pb) = self.scratch[b] else { continue };
                let i = self.pair_index(a, b);
                self.pairs[i].push(pa, pb, &self.config);
            }
        }
        report
    }

    /// [`update`](Self::update) for each configuration in turn.
    pub fn extend<'c>(&mut self, configurations: impl IntoIterator<Item = &'c Configuration>) {
        for c in configurations {
            self.update(c.stamp_ns, &c.poses);
        }
    }

    /// The model comparison for the ordered pair `(a, b)` (anchors in `a`'s axes first); `None`
    /// for `a == b`, an index out of range, or fewer than two frames with both seen. `(a, b)`
    /// and `(b, a)` are the same fit, with the boxes swapped.
    #[must_use]
    pub fn pair_model(&self, a: usize, b: usize) -> Option<PairModel> {
        if a == b || a >= self.n || b >= self.n {
            return None;
        }
        let (lo, hi) = (a.min(b), a.max(b));
        let sizes = [self.sizes[lo], self.sizes[hi]];
        let m = self.pairs[self.pair_index(lo, hi)].model(lo, hi, &self.config, sizes)?;
        Some(if a < b {
            m
        } else {
            PairModel {
                boxes: [a, b],
                anchor_in_boxes: m.anchor_in_boxes.map(|[p, q]| [q, p]),
                ..m
            }
        })
    }

    /// The model comparison for every pair `a < b` with at least two frames.
    #[must_use]
    pub fn pair_models(&self) -> Vec<PairModel> {
        let mut out = Vec::new();
        for a in 0..self.n {
            for b in a + 1..self.n {
                out.extend(self.pair_model(a, b));
            }
        }
        out
    }

    /// The hinges the model comparison finds, pairs `a < b` in order.
    #[must_use]
    pub fn hinges(&self) -> Vec<DetectedHinge> {
        let mut out = Vec::new();
        for m in self.pair_models() {
            let (true, Some([c_a, c_b])) = (m.hinge, m.anchor_in_boxes) else {
                continue;
            };
            let st = &self.pairs[self.pair_index(m.boxes[0], m.boxes[1])];
            let Some((pa, pb)) = st.last_poses else {
                continue;
            };
            let wa = pa.transform_point(c_a);
            let wb = pb.transform_point(c_b);
            out.push(DetectedHinge {
                boxes: m.boxes,
                anchor: [(wa[0] + wb[0]) / 2.0, (wa[1] + wb[1]) / 2.0],
                anchor_in_boxes: [c_a, c_b],
                confidence: m.posterior[1],
            });
        }
        out
    }

    /// The paper's matrix from the model comparison: the anchor of each detected hinge, in the
    /// row box's axes, at `(a, b)` and `(b, a)`; NaN elsewhere.
    #[must_use]
    pub fn hinge_matrix(&self) -> HingeMatrix {
        let mut m = HingeMatrix::empty(self.n);
        for h in self.hinges() {
            let [a, b] = h.boxes;
            m.set(a, b, h.anchor_in_boxes[0]);
            m.set(b, a, h.anchor_in_boxes[1]);
        }
        m
    }

    /// The paper's rule for the ordered pair `(a, b)` (centres in `a`'s axes); `None` for
    /// `a == b` or an index out of range.
    #[must_use]
    pub fn paper_joint(&self, a: usize, b: usize) -> Option<PaperJoint> {
        if a == b || a >= self.n || b >= self.n {
            return None;
        }
        let (lo, hi) = (a.min(b), a.max(b));
        let st = &self.pairs[self.pair_index(lo, hi)];
        let (mine, other) = if a < b {
            (&st.centres_a, &st.centres_b)
        } else {
            (&st.centres_b, &st.centres_a)
        };
        let cfg = &self.config;
        let passes = |mo: &Moments| {
            mo.n >= cfg.paper_min_centres.max(2) && mo.variance() < cfg.paper_variance_m2
        };
        let spread_ok = st.clusters.len() >= cfg.min_distinct_angles.max(3);
        Some(PaperJoint {
            boxes: [a, b],
            centres: mine.n,
            small_rotations: st.small_rotations,
            mean_m: if mine.n > 0 { mine.mean } else { [f64::NAN; 2] },
            variance_m2: mine.variance(),
            joint: spread_ok && passes(mine) && passes(other),
        })
    }

    /// The paper's rule for every ordered pair `(a, b)`, `a != b`.
    #[must_use]
    pub fn paper_joints(&self) -> Vec<PaperJoint> {
        let mut out = Vec::new();
        for a in 0..self.n {
            for b in 0..self.n {
                out.extend(self.paper_joint(a, b));
            }
        }
        out
    }

    /// The paper's matrix from its own rule: the mean centre where it declares a joint.
    #[must_use]
    pub fn paper_matrix(&self) -> HingeMatrix {
        let mut m = HingeMatrix::empty(self.n);
        for j in self.paper_joints() {
            if j.joint {
                m.set(j.boxes[0], j.boxes[1], j.mean_m);
            }
        }
        m
    }
}

/// The centre of the relative rotation from relative pose `(r_i, phi_i)` to `(r_f, phi_f)` of a
/// box `b` in another box `a`'s axes (paper III-C step 3, in the relative form):
/// `c = (r_i + r_f)/2 + perp(r_f - r_i) / (2 tan(dth/2))`, `perp(d) = (-d_y, d_x)`, `dth` the
/// wrapped change of `phi`. `None` when `|dth|` is below `min_rotation_rad` (a rigid move or a
/// translation) or an input is not finite.
///
/// ```
/// use slp_perception::hinge::rotation_centre;
/// // b's origin turned a quarter turn about a's origin.
/// let c = rotation_centre([1.0, 0.0], 0.0, [0.0, 1.0], std::f64::consts::FRAC_PI_2, 0.01).unwrap();
/// assert!(c[0].abs() < 1e-12 && c[1].abs() < 1e-12);
/// ```
#[must_use]
pub fn rotation_centre(
    r_i: [f64; 2],
    phi_i: f64,
    r_f: [f64; 2],
    phi_f: f64,
    min_rotation_rad: f64,
) -> Option<[f64; 2]> {
    let dth = wrap_angle(phi_f - phi_i);
    if dth.is_nan() || dth.abs() < min_rotation_rad {
        return None;
    }
    let d = [r_f[0] - r_i[0], r_f[1] - r_i[1]];
    let k = 1.0 / (2.0 * (dth / 2.0).tan());
    let c = [
        (r_i[0] + r_f[0]) / 2.0 - d[1] * k,
        (r_i[1] + r_f[1]) / 2.0 + d[0] * k,
    ];
    (c[0].is_finite() && c[1].is_finite()).then_some(c)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pair_index_is_dense() {
        let d = HingeDetector::new(5, HingeConfig::default());
        let mut seen = Vec::new();
        for a in 0..5 {
            for b in a + 1..5 {
                seen.push(d.pair_index(a, b));
            }
        }
        assert_eq!(seen, (0..10).collect::<Vec<_>>());
    }

    #[test]
    fn centre_below_threshold_or_nan_is_none() {
        assert!(rotation_centre([0.1, 0.0], 0.0, [0.2, 0.0], 0.001, 0.01).is_none());
        assert!(rotation_centre([f64::NAN, 0.0], 0.0, [0.2, 0.0], 1.0, 0.01).is_none());
        assert!(rotation_centre([0.1, 0.0], f64::NAN, [0.2, 0.0], 1.0, 0.01).is_none());
    }
}
