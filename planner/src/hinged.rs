//! Two boxes joined by a hinge (a revolute joint about the vertical axis): the viscous
//! quasi-static model of [`crate::viscous`] extended to the pair, and a learner for its
//! parameters.
//!
//! # The model
//! Each box `i` keeps its own viscous resistance, the diagonal "resistance matrix"
//! `R_i = diag(alpha1_i, alpha1_i, alpha2_i)` on its twist `xi_i = (v_i, w_i)` (centre velocity,
//! rotation rate): friction wrench `-R_i xi_i` about the box's centre. The pin at the anchor
//! transmits a force `lambda` (on the pushed box; `-lambda` on the other) and makes the anchor's
//! velocity the same in both boxes:
//!
//! ```text
//! G xi = 0,   G = [ I  J r_p | -I  -J r_o ]        (2 rows; r = anchor minus centre, J r = (-r_y, r_x))
//! ```
//!
//! The pusher acts on the pushed box `p` at the contact point `c`. Quasi-static balance is
//! `R xi = G^T lambda + W_d^T F`, with `W_d` the wrench of the pusher force's direction(s) at
//! `c`. With `xi = R^-1 (G^T lambda + W_d^T F)` the unknowns reduce to `(lambda, F)` and the
//! constraints (pin, and the contact's velocity rows `W_c`) give the Schur complement
//!
//! ```text
//! [G; W_c] R^-1 [G; W_d]^T (lambda, F) = (0, 0, v_contact)
//! ```
//!
//! a 4 x 4 system (sticking contact: the contact point moves with the pusher, `W_c = W_d` = the
//! two point-velocity rows; sliding: the normal row only, the force on the friction cone's edge
//! `d = n + sigma mu t`). For sticking and for a frictionless pusher it is exactly the KKT
//! system of "minimise the dissipation `xi^T R xi` subject to the pin and the contact's velocity
//! constraint", so the system matrix is symmetric positive definite: `G` has `-I` in the other
//! box's columns, so no combination of its rows is a contact row, and `R` is positive definite.
//! No bend is singular (straight pair, anchor at a corner, push line through the anchor are
//! ordinary cases); the tests check each against an independent solution.
//!
//! Kinematics of a position-controlled push depend on the four parameters only through
//! `c_0`, `c_1` and the ratio `alpha1_1 / alpha1_0`; the force scales with `alpha1_0`.
//!
//! # Pushes
//! [`HingedPair::simulate`] integrates a [`PairPush`] (one box of the pair pushed with either
//! [`PusherMotion`]): [`PusherMotion::BodyNormal`] with RK4 on `(x_p, y_p, theta_p, bend)`
//! (steps of at most [`BODY_NORMAL_STEP_M`] of pusher travel; the pushed box's body twist
//! depends on the bend alone; a step
//! in which the bend reaches a limit is cut where it does, so the lock's kink costs no accuracy;
//! [`HingedPair::simulate_times`] gives the outcomes at several durations from one integration);
//! [`PusherMotion::WorldStraight`] with the midpoint steps and the contact re-closing of
//! [`crate::push::simulate`]. The other box's pose is always rebuilt from the pushed box's pose
//! and the bend, so the anchor never drifts apart.
//!
//! Where the boxes touch, [`HingedPair::with_bend_limits`] (from [`HingedPair::bend_range`])
//! turns the contact into a one-sided lock: at a limit, while the push drives the bend further,
//! the pair moves as one rigid body (one more row in the Schur system, the lock's moment).
//! Without limits the boxes pass through each other and [`PairOutcome::overlapped`] says so.
//!
//! # Viscous against Coulomb
//! Viscous damping grows with speed and Coulomb friction does not, so in a Coulomb world a box
//! dragged slowly by the hinge resists more, relative to the pushed one, than one viscous
//! coefficient per box says. [`HingedPair::coulomb_equivalent`] scales each box's damping by
//! its own mean speed over the push (iterated). Against the simulator
//! (`tests/hinged_sim.rs`, six arm pushes of the built-in `hinged-pair`) the pair with the
//! pusher-speed equivalent is off by up to 8.6 mm (mean 3.3), the speed-scaled one by up to
//! 2.2 mm (mean 1.4), which is what the single-box model achieves on the lone box (2.8, 1.4).
//!
//! # The articulated configuration
//! A pair is one object with four coordinates, [`ArticulatedPose`]: box 0's pose (the base) and
//! the bend `theta_1 - theta_0`. [`HingedPair::poses`] and [`HingedPair::config`] convert.
//!
//! # Learning
//! [`PairEkf`]: the iterated EKF of [`crate::learner::LogEkf`] on the four log-dampings, with
//! both boxes' observed final poses (6 rows) and, when there is one, the mean pusher force.
//! Without a force the overall scale is unobserved (its covariance stays at the prior), exactly
//! as for one box: the kinematics fix `c_0`, `c_1` and `alpha1_1 / alpha1_0`.
//! [`PairEkf::with_speed_scaling`] learns the same four numbers as parameters at 1 m/s through
//! [`HingedPair::coulomb_equivalent`] (the boxes' friction loads and `c`s).
//!
//! # For the planner and the executor
//! - State: a detected pair is one articulated object, [`ArticulatedPose`] (box 0's pose and the
//!   bend), 4 coordinates instead of 6; the RRT samples the base pose as for a box and the bend
//!   uniformly in the free range ([`HingedPair::bend_range`] with the collision margin), and its
//!   goal test takes both boxes' goal poses ([`HingedPair::poses`]).
//! - Steering: a push of either box is a [`PairPush`]; [`HingedPair::simulate`] (or
//!   [`PairEkf::predict`]) gives both boxes' poses, so one primitive moves two footprints.
//! - Collisions: [`HingedPair::footprints`] against the other boxes and the table as for two
//!   boxes; the pair's own two footprints are not tested against each other (the bend limits
//!   keep them apart); the pusher path is the pushed box's, so [`PairPush::single`] gives the
//!   single-box [`Push`] for the existing reach and sweep checks.
//! - Switching mid-mission: when the hinge detector reports `[a, b]` with an anchor, build the
//!   pair with [`HingedPair::from_world_anchor`] from the last observed poses, add the limits,
//!   seed its learner from the two single-box filters ([`PairEkf::from_single`]) and replan.

use nalgebra::{DMatrix, DVector, Matrix4};
use serde::{Deserialize, Serialize};
use slp_hal::PlanarPose;

use crate::error::{PlannerError, finite, positive};
use crate::geometry::{Footprint, overlap};
use crate::learner::{Noise, Observation};
use crate::push::{
    BoxSize, Contact, ContactMode, Edge, Push, PusherMotion, STRAIGHT_STEPS, Twist, advance, rotate,
};
use crate::viscous::Viscous;

/// How far apart the anchor's images in the two boxes may be in a push's start poses, metres
/// (the scenario format's hinge tolerance).
pub const ANCHOR_TOLERANCE_M: f64 = 0.002;

/// The longest RK4 step of a [`PusherMotion::BodyNormal`] pair push, in metres of pusher travel
/// (a quasi-static push's state moves with the pusher's travel, not with time). 5 mm: over the
/// planner's 8 cm push, against steps four times shorter, over the test's geometries, edges,
/// offsets and start bends, the median error is 3e-7 m or rad and the worst 8e-5 (a push that
/// folds the pair by two radians). 50 steps per push, as before, cost three times as much
/// for a worst of 1e-6.
pub const BODY_NORMAL_STEP_M: f64 = 0.005;

/// Secant steps that find where, inside an RK4 step, the bend reaches its limit.
const EVENT_ITERATIONS: usize = 6;

/// How close to the limit the secant's bend must come, radians.
const EVENT_TOLERANCE_RAD: f64 = 1e-10;

/// `a` wrapped into `(-pi, pi]`.
fn wrap(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    let w = a - t * (a / t).round();
    if w <= -std::f64::consts::PI { w + t } else { w }
}

/// A hinged pair as one articulated object: box 0's pose and the bend `theta_1 - theta_0`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ArticulatedPose {
    /// Box 0's pose.
    pub base: PlanarPose,
    /// `theta_1 - theta_0`, radians, wrapped into `(-pi, pi]`.
    pub bend_rad: f64,
}

/// The range of bends over which the two footprints stay apart (see
/// [`HingedPair::bend_range`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum BendRange {
    /// `lo_rad < bend < hi_rad` (`lo_rad` may be below `-pi`, `hi_rad` above `pi`: the interval
    /// is the connected one that holds the bend asked about, unwrapped).
    Limited {
        /// Lower end, radians.
        lo_rad: f64,
        /// Upper end, radians.
        hi_rad: f64,
    },
    /// The boxes never touch (an anchor on a long link): every bend is free.
    Free,
}

impl BendRange {
    /// Whether `bend_rad` lies inside the range (a bend off by whole turns counts).
    #[must_use]
    pub fn contains(&self, bend_rad: f64) -> bool {
        match *self {
            Self::Free => true,
            Self::Limited { lo_rad, hi_rad } => {
                let mid = 0.5 * (lo_rad + hi_rad);
                let b = mid + wrap(bend_rad - mid);
                b > lo_rad && b < hi_rad
            }
        }
    }
}

/// Two boxes joined by a hinge, with their viscous parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HingedPair {
    /// The two footprints.
    pub sizes: [BoxSize; 2],
    /// The anchor in box 0's body axes and in box 1's, metres.
    pub anchor_in_boxes: [[f64; 2]; 2],
    /// Each box's viscous parameters.
    pub params: [Viscous; 2],
    /// The bends `[lo, hi]` (radians, `theta_1 - theta_0`) at which the boxes touch, if any
    /// ([`HingedPair::with_bend_limits`]): there the pair moves as one rigid body while the push
    /// drives the bend further (a one-sided lock; the pin takes the contact's force, the lock
    /// its moment). `None`: the boxes pass through each other (see [`PairOutcome::overlapped`]).
    #[serde(default)]
    pub bend_limits_rad: Option<[f64; 2]>,
    /// The bends `[lo, hi]` a plan may take the pair to, inside the limits
    /// ([`HingedPair::with_plan_bends`]); `None`: the limits. A model's limits are where it
    /// predicts the boxes to touch; a detected pair's real contact may come earlier (the
    /// camera's footprints are short, the anchor a few millimetres off) and touching boxes are
    /// one blob to the camera, so a plan may keep to bends the camera has told apart while the
    /// predictions keep the physical lock where the model has it. The executor does not set
    /// them (tried: the built-in `hinged-pair` then lost a box after 5 pushes; see
    /// `planner/NOTES.md`); it narrows the limits instead.
    #[serde(default)]
    pub plan_bends_rad: Option<[f64; 2]>,
}

/// How close to a bend limit a solve counts as at the limit, radians.
pub const LIMIT_EPS_RAD: f64 = 1e-9;

/// A push of one box of a hinged pair.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PairPush {
    /// Both boxes' poses at the start; the anchor's two images must lie within
    /// [`ANCHOR_TOLERANCE_M`] (the pushed box's pose and the bend are used, the other box is
    /// rebuilt from them).
    pub start: [PlanarPose; 2],
    /// Which box (0 or 1) is pushed.
    pub pushed: usize,
    /// Its pushed face.
    pub edge: Edge,
    /// Offset of the push point along [`Edge::tangent`], metres (as [`Push::offset_m`]).
    pub offset_m: f64,
    /// The pusher's motion.
    pub motion: PusherMotion,
    /// Duration, s.
    pub duration_s: f64,
    /// Pusher radius, m (matters for [`PusherMotion::WorldStraight`] only).
    pub pusher_radius_m: f64,
}

impl PairPush {
    /// The same push as a single-box [`Push`] of the pushed box of `pair`.
    #[must_use]
    pub fn single(&self, pair: &HingedPair) -> Push {
        let p = self.pushed.min(1);
        Push {
            start: self.start[p],
            size: pair.sizes[p],
            edge: self.edge,
            offset_m: self.offset_m,
            motion: self.motion,
            duration_s: self.duration_s,
            pusher_radius_m: self.pusher_radius_m,
        }
    }
}

/// The quasi-static answer at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairSolution {
    /// Each box's twist in its own body axes (index = box id).
    pub twists: [Twist; 2],
    /// The pusher's force on the pushed box, its body axes, N.
    pub force_n: [f64; 2],
    /// The pin's force on the pushed box, its body axes, N (the other box gets the opposite).
    pub pin_force_n: [f64; 2],
    /// Sticking, sliding or separating.
    pub mode: ContactMode,
    /// Whether the pair is at a bend limit and moves as one rigid body.
    pub locked: bool,
    /// The limit's moment on the pushed box, N m (the other box gets the opposite); 0 unless
    /// `locked`.
    pub limit_moment_nm: f64,
}

/// The result of a pair push.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PairOutcome {
    /// Both boxes' final poses.
    pub poses: [PlanarPose; 2],
    /// The final bend `theta_1 - theta_0`, radians, unwrapped from the start's.
    pub bend_rad: f64,
    /// Mean pusher force magnitude over the contact, N.
    pub mean_force_n: f64,
    /// Time in contact, s.
    pub contact_time_s: f64,
    /// Whether the two footprints overlapped at some step: the model ignores box-box contact,
    /// so such a prediction is not physical.
    pub overlapped: bool,
}

impl HingedPair {
    /// A pair; sizes positive, anchors finite, parameters valid.
    ///
    /// # Errors
    /// [`PlannerError::NotFinite`], [`PlannerError::DegenerateBox`],
    /// [`PlannerError::BadParameter`].
    pub fn new(
        sizes: [BoxSize; 2],
        anchor_in_boxes: [[f64; 2]; 2],
        params: [Viscous; 2],
    ) -> Result<Self, PlannerError> {
        for s in sizes {
            s.check()?;
        }
        for a in anchor_in_boxes {
            finite(a[0], "anchor x")?;
            finite(a[1], "anchor y")?;
        }
        for v in params {
            Viscous::new(v.alpha1, v.alpha2)?;
        }
        Ok(Self {
            sizes,
            anchor_in_boxes,
            params,
            bend_limits_rad: None,
            plan_bends_rad: None,
        })
    }

    /// The same pair with the boxes' contact as bend limits: `range` from
    /// [`HingedPair::bend_range`] ([`BendRange::Free`] means no limits).
    #[must_use]
    pub fn with_bend_limits(mut self, range: BendRange) -> Self {
        self.bend_limits_rad = match range {
            BendRange::Limited { lo_rad, hi_rad } => Some([lo_rad, hi_rad]),
            BendRange::Free => None,
        };
        self
    }

    /// The same pair whose plans keep to bends in `[lo_rad, hi_rad]` (within the limits, if
    /// any: the intersection; an empty one, or non-finite bounds, give `None`, the limits).
    #[must_use]
    pub fn with_plan_bends(mut self, lo_rad: f64, hi_rad: f64) -> Self {
        let [lo, hi] = self
            .bend_limits_rad
            .map_or([lo_rad, hi_rad], |[l, h]| [lo_rad.max(l), hi_rad.min(h)]);
        self.plan_bends_rad = (lo.is_finite() && hi.is_finite() && lo <= hi).then_some([lo, hi]);
        self
    }

    /// The bends a plan may take the pair to: [`HingedPair::plan_bends_rad`], else the limits.
    #[must_use]
    pub fn plan_range_rad(&self) -> Option<[f64; 2]> {
        self.plan_bends_rad.or(self.bend_limits_rad)
    }

    /// A pair from both boxes' poses and the anchor in the world (as a scenario's `[[hinge]]`
    /// or the hinge detector gives it).
    ///
    /// # Errors
    /// As [`HingedPair::new`]; a non-finite pose.
    pub fn from_world_anchor(
        poses: [PlanarPose; 2],
        anchor_world_m: [f64; 2],
        sizes: [BoxSize; 2],
        params: [Viscous; 2],
    ) -> Result<Self, PlannerError> {
        for p in poses {
            if !p.is_finite() {
                return Err(PlannerError::NotFinite { what: "box pose" });
            }
        }
        Self::new(
            sizes,
            [
                poses[0].inverse_transform_point(anchor_world_m),
                poses[1].inverse_transform_point(anchor_world_m),
            ],
            params,
        )
    }

    /// The same geometry with other parameters.
    ///
    /// # Errors
    /// Invalid parameters.
    pub fn with_params(&self, params: [Viscous; 2]) -> Result<Self, PlannerError> {
        let mut p = Self::new(self.sizes, self.anchor_in_boxes, params)?;
        p.bend_limits_rad = self.bend_limits_rad;
        p.plan_bends_rad = self.plan_bends_rad;
        Ok(p)
    }

    /// The viscous pair equivalent to two Coulomb boxes for `push`: box `i` with friction times
    /// weight `mu_weight_n[i]` and the Coulomb-equivalent length `c_m[i]`
    /// ([`crate::CoulombPatch::equivalent_c_m`]) gets `alpha1_i = mu_i W_i / s_i`,
    /// `alpha2_i = alpha1_i c_i^2`, with `s_i = sqrt(|v_i|^2 + c_i^2 w_i^2)` the box's mean
    /// speed over the push (the ellipsoidal limit surface: pure translation resisted by
    /// `mu W`, pure rotation by `mu W c`). Viscous damping is proportional to speed and Coulomb
    /// friction is not, so a box dragged slowly resists a Coulomb push more than one viscous
    /// coefficient for both would say; `s_i` comes from the pair's own prediction, iterated
    /// `iterations` times from `s_i` = the pusher's speed. The kinematics depend only on the
    /// ratio of the `alpha1`s and the `c`s.
    ///
    /// # Errors
    /// Non-positive or non-finite inputs; the push's errors.
    pub fn coulomb_equivalent(
        &self,
        push: &PairPush,
        mu_weight_n: [f64; 2],
        c_m: [f64; 2],
        iterations: usize,
    ) -> Result<Self, PlannerError> {
        for v in mu_weight_n.into_iter().chain(c_m) {
            finite(v, "Coulomb equivalent input")?;
            if v <= 0.0 {
                return Err(PlannerError::BadParameter {
                    name: "mu_weight_n or c_m",
                    value: v,
                    expected: "> 0",
                });
            }
        }
        self.check_push(push)?;
        let v0 = push.single(self).pusher_travel_m() / push.duration_s;
        let at = |s: [f64; 2]| -> Result<Self, PlannerError> {
            let a = [0, 1].map(|i| mu_weight_n[i] / s[i].max(1e-3 * v0));
            self.with_params([
                Viscous::new(a[0], a[0] * c_m[0] * c_m[0])?,
                Viscous::new(a[1], a[1] * c_m[1] * c_m[1])?,
            ])
        };
        let mut pair = at([v0, v0])?;
        for _ in 0..iterations {
            let out = pair.simulate(push)?;
            let s = [0, 1].map(|i| {
                let (a, b) = (push.start[i], out.poses[i]);
                let d = (b.x_m - a.x_m).hypot(b.y_m - a.y_m);
                let w = wrap(b.theta_rad - a.theta_rad);
                d.hypot(c_m[i] * w) / push.duration_s
            });
            pair = at(s)?;
        }
        Ok(pair)
    }

    /// The anchor in the world as box `i` at `pose` carries it.
    #[must_use]
    pub fn anchor_world(&self, i: usize, pose: &PlanarPose) -> [f64; 2] {
        pose.transform_point(self.anchor_in_boxes[i.min(1)])
    }

    /// Distance between the anchor's two images, metres (0 for poses that respect the hinge).
    #[must_use]
    pub fn anchor_gap_m(&self, poses: &[PlanarPose; 2]) -> f64 {
        let a = self.anchor_world(0, &poses[0]);
        let b = self.anchor_world(1, &poses[1]);
        (a[0] - b[0]).hypot(a[1] - b[1])
    }

    /// Box `1 - known`'s pose when box `known` is at `pose` and the bend `theta_1 - theta_0` is
    /// `bend_rad`.
    #[must_use]
    pub fn other_pose(&self, known: usize, pose: &PlanarPose, bend_rad: f64) -> PlanarPose {
        let k = known.min(1);
        let o = 1 - k;
        let theta = if k == 0 {
            pose.theta_rad + bend_rad
        } else {
            pose.theta_rad - bend_rad
        };
        let anchor = pose.transform_point(self.anchor_in_boxes[k]);
        let arm = rotate(theta, self.anchor_in_boxes[o]);
        PlanarPose::new(anchor[0] - arm[0], anchor[1] - arm[1], theta)
    }

    /// Both poses of an articulated configuration.
    #[must_use]
    pub fn poses(&self, cfg: &ArticulatedPose) -> [PlanarPose; 2] {
        [cfg.base, self.other_pose(0, &cfg.base, cfg.bend_rad)]
    }

    /// The articulated configuration of two observed poses (box 0's pose, the bend; box 1's
    /// position is not used: see [`HingedPair::anchor_gap_m`] for how far it is off).
    #[must_use]
    pub fn config(poses: &[PlanarPose; 2]) -> ArticulatedPose {
        ArticulatedPose {
            base: poses[0],
            bend_rad: wrap(poses[1].theta_rad - poses[0].theta_rad),
        }
    }

    /// Both footprints of a configuration (for collision checks against other objects).
    #[must_use]
    pub fn footprints(&self, cfg: &ArticulatedPose) -> [Footprint; 2] {
        let [a, b] = self.poses(cfg);
        [
            Footprint::new(a, self.sizes[0]),
            Footprint::new(b, self.sizes[1]),
        ]
    }

    /// Whether the two footprints come closer than `margin_m` at `bend_rad` (interiors overlap
    /// for `margin_m <= 0`).
    #[must_use]
    pub fn self_overlap(&self, bend_rad: f64, margin_m: f64) -> bool {
        let [a, b] = self.footprints(&ArticulatedPose {
            base: PlanarPose::default(),
            bend_rad,
        });
        overlap(&a, &b, margin_m)
    }

    /// The connected range of bends around `bend_rad` over which the footprints keep
    /// `margin_m` apart: scanned in 0.01 rad steps either way, each end refined by bisection to
    /// 1e-9 rad.
    ///
    /// # Errors
    /// [`PlannerError::NotFinite`]; [`PlannerError::BadParameter`] when the footprints already
    /// collide at `bend_rad`.
    pub fn bend_range(&self, bend_rad: f64, margin_m: f64) -> Result<BendRange, PlannerError> {
        finite(bend_rad, "bend")?;
        finite(margin_m, "margin")?;
        if self.self_overlap(bend_rad, margin_m) {
            return Err(PlannerError::BadParameter {
                name: "bend_rad",
                value: bend_rad,
                expected: "a bend at which the two boxes do not collide",
            });
        }
        let step = 0.01;
        let n = (std::f64::consts::TAU / step).ceil() as usize;
        let mut ends = [0.0; 2];
        for (e, dir) in ends.iter_mut().zip([-1.0, 1.0]) {
            let hit =
                (1..=n).find(|&k| self.self_overlap(bend_rad + dir * step * k as f64, margin_m));
            let Some(k) = hit else {
                return Ok(BendRange::Free);
            };
            let (mut free, mut hit) = (
                bend_rad + dir * step * (k - 1) as f64,
                bend_rad + dir * step * k as f64,
            );
            while (hit - free).abs() > 1e-9 {
                let mid = 0.5 * (free + hit);
                if self.self_overlap(mid, margin_m) {
                    hit = mid;
                } else {
                    free = mid;
                }
            }
            *e = free;
        }
        Ok(BendRange::Limited {
            lo_rad: ends[0],
            hi_rad: ends[1],
        })
    }

    /// The quasi-static solve for one instant: box `pushed` with `contact` (in its body axes),
    /// at bend `theta_1 - theta_0 = bend_rad`.
    ///
    /// # Errors
    /// Bad inputs; [`PlannerError::NoSolution`] for a sliding contact that jams.
    pub fn solve_contact(
        &self,
        pushed: usize,
        bend_rad: f64,
        contact: &Contact,
    ) -> Result<PairSolution, PlannerError> {
        if pushed > 1 {
            return Err(PlannerError::BadParameter {
                name: "pushed",
                value: pushed as f64,
                expected: "0 or 1",
            });
        }
        finite(bend_rad, "bend")?;
        for (v, what) in [
            (contact.point_m[0], "contact point"),
            (contact.point_m[1], "contact point"),
            (contact.normal[0], "contact normal"),
            (contact.normal[1], "contact normal"),
            (contact.pusher_velocity_m_s[0], "pusher velocity"),
            (contact.pusher_velocity_m_s[1], "pusher velocity"),
            (contact.mu_pusher, "pusher friction"),
        ] {
            finite(v, what)?;
        }
        if contact.mu_pusher < 0.0 {
            return Err(PlannerError::BadParameter {
                name: "mu_pusher",
                value: contact.mu_pusher,
                expected: ">= 0",
            });
        }
        let nn = contact.normal[0].hypot(contact.normal[1]);
        if (nn - 1.0).abs() > 1e-6 {
            return Err(PlannerError::BadParameter {
                name: "contact normal length",
                value: nn,
                expected: "1",
            });
        }
        self.solve_at(pushed, bend_rad, contact)
    }

    /// The solve with the bend limits: locked when at a limit and the free motion would cross
    /// it.
    fn solve_at(
        &self,
        p: usize,
        bend_rad: f64,
        contact: &Contact,
    ) -> Result<PairSolution, PlannerError> {
        let free = self.solve_unchecked(p, bend_rad, contact, false)?;
        if let Some([lo, hi]) = self.bend_limits_rad {
            let rate = free.twists[1].w_rad_s - free.twists[0].w_rad_s;
            if (bend_rad >= hi - LIMIT_EPS_RAD && rate > 0.0)
                || (bend_rad <= lo + LIMIT_EPS_RAD && rate < 0.0)
            {
                return self.solve_unchecked(p, bend_rad, contact, true);
            }
        }
        Ok(free)
    }

    /// `bend_rad` clamped into the limits.
    fn clamp_bend(&self, bend_rad: f64) -> f64 {
        match self.bend_limits_rad {
            Some([lo, hi]) => bend_rad.clamp(lo, hi),
            None => bend_rad,
        }
    }

    fn solve_unchecked(
        &self,
        p: usize,
        bend_rad: f64,
        contact: &Contact,
        lock: bool,
    ) -> Result<PairSolution, PlannerError> {
        let o = 1 - p;
        let n = contact.normal;
        let t = [n[1], -n[0]];
        let vp = contact.pusher_velocity_m_s;
        let vn = vp[0] * n[0] + vp[1] * n[1];
        if vn <= 0.0 {
            return Ok(PairSolution {
                twists: [Twist::default(); 2],
                force_n: [0.0; 2],
                pin_force_n: [0.0; 2],
                mode: ContactMode::Separating,
                locked: false,
                limit_moment_nm: 0.0,
            });
        }
        // The other box's heading relative to the pushed one.
        let phi = if p == 0 { bend_rad } else { -bend_rad };
        let rp = self.anchor_in_boxes[p];
        let q = rotate(phi, self.anchor_in_boxes[o]);
        let (vp_, vo_) = (self.params[p], self.params[o]);
        let rinv = [
            1.0 / vp_.alpha1,
            1.0 / vp_.alpha1,
            1.0 / vp_.alpha2,
            1.0 / vo_.alpha1,
            1.0 / vo_.alpha1,
            1.0 / vo_.alpha2,
        ];
        let g1 = [1.0, 0.0, -rp[1], -1.0, 0.0, q[1]];
        let g2 = [0.0, 1.0, rp[0], 0.0, -1.0, -q[0]];
        let c = contact.point_m;
        let row = |e: [f64; 2]| [e[0], e[1], c[0] * e[1] - c[1] * e[0], 0.0, 0.0, 0.0];
        let zero = [0.0; 6];
        // Row 2: the lock (no bend rate, a moment pair), or unused.
        let l = if lock {
            [0.0, 0.0, 1.0, 0.0, 0.0, -1.0]
        } else {
            zero
        };
        let solve = |cr: &[[f64; 6]; 5], dr: &[[f64; 6]; 5], rhs: [f64; 5], pad: [bool; 5]| {
            schur(&rinv, cr, dr, rhs, pad).ok_or(PlannerError::NoSolution {
                what: "hinged pair: singular contact system",
            })
        };
        let finish = |xi: [f64; 6], force: [f64; 2], y: [f64; 5], mode| {
            let vo = rotate(-phi, [xi[3], xi[4]]);
            let mut twists = [Twist::default(); 2];
            twists[p] = Twist::new(xi[0], xi[1], xi[2]);
            twists[o] = Twist::new(vo[0], vo[1], xi[5]);
            PairSolution {
                twists,
                force_n: force,
                pin_force_n: [y[0], y[1]],
                mode,
                locked: lock,
                limit_moment_nm: if lock { y[2] } else { 0.0 },
            }
        };
        let pad = [false, false, !lock, false, false];
        // Sliding: the force along `d` on the cone's edge, the normal velocity imposed.
        let slide = |d: [f64; 2]| -> Result<PairSolution, PlannerError> {
            let cr = [g1, g2, l, row(n), zero];
            let dr = [g1, g2, l, row(d), zero];
            let mut pad1 = pad;
            pad1[4] = true;
            let (xi, y) = solve(&cr, &dr, [0.0, 0.0, 0.0, vn, 0.0], pad1)?;
            if y[3] <= 0.0 {
                return Err(PlannerError::NoSolution {
                    what: "hinged pair: sliding contact jams (no normal motion)",
                });
            }
            Ok(finish(
                xi,
                [y[3] * d[0], y[3] * d[1]],
                y,
                ContactMode::Sliding,
            ))
        };
        let mu = contact.mu_pusher;
        if mu == 0.0 {
            return slide(n);
        }
        let rows = [g1, g2, l, row([1.0, 0.0]), row([0.0, 1.0])];
        let (xi, y) = solve(&rows, &rows, [0.0, 0.0, 0.0, vp[0], vp[1]], pad)?;
        let f = [y[3], y[4]];
        let fn_ = f[0] * n[0] + f[1] * n[1];
        let ft = f[0] * t[0] + f[1] * t[1];
        // A sticking force that would pull (fn <= 0) is no answer: the pusher slides instead.
        if fn_ > 0.0 && ft.abs() <= mu * fn_ * (1.0 + 1e-12) {
            return Ok(finish(xi, f, y, ContactMode::Sticking));
        }
        let sigma = ft.signum();
        slide([n[0] + sigma * mu * t[0], n[1] + sigma * mu * t[1]])
    }

    /// Checks a pair push: the single-box checks of [`Push::check`] on the pushed box, `pushed`
    /// in 0..2, start poses that respect the hinge.
    ///
    /// # Errors
    /// The matching [`PlannerError`].
    pub fn check_push(&self, push: &PairPush) -> Result<(), PlannerError> {
        if push.pushed > 1 {
            return Err(PlannerError::BadParameter {
                name: "pushed",
                value: push.pushed as f64,
                expected: "0 or 1",
            });
        }
        push.single(self).check()?;
        let other = push.start[1 - push.pushed];
        if !other.is_finite() {
            return Err(PlannerError::NotFinite {
                what: "other box's start pose",
            });
        }
        let gap = self.anchor_gap_m(&push.start);
        if gap > ANCHOR_TOLERANCE_M {
            return Err(PlannerError::BadParameter {
                name: "anchor gap at the start poses, m",
                value: gap,
                expected: "<= 0.002 (the start poses must respect the hinge)",
            });
        }
        if let Some([lo, hi]) = self.bend_limits_rad {
            let bend = push.start[1].theta_rad - push.start[0].theta_rad;
            if bend < lo - 1e-6 || bend > hi + 1e-6 {
                return Err(PlannerError::BadParameter {
                    name: "start bend, rad",
                    value: bend,
                    expected: "within the pair's bend limits",
                });
            }
        }
        Ok(())
    }

    /// Integrates a pair push (see the module docs).
    ///
    /// # Errors
    /// [`HingedPair::check_push`]'s errors and the solve's.
    pub fn simulate(&self, push: &PairPush) -> Result<PairOutcome, PlannerError> {
        self.check_push(push)?;
        let (velocity_m_s, mu_pusher) = match push.motion {
            PusherMotion::BodyNormal { speed_m_s } => {
                let mut out = None;
                self.body_normal(push, speed_m_s, &[push.duration_s], &mut |_, o| {
                    out = Some(o);
                })?;
                return out.ok_or(PlannerError::NoSolution {
                    what: "hinged pair push: no outcome",
                });
            }
            PusherMotion::WorldStraight {
                velocity_m_s,
                mu_pusher,
            } => (velocity_m_s, mu_pusher),
        };
        // The pusher's centre moves along a straight world line: midpoint steps with the
        // contact re-closed after each.
        let p = push.pushed;
        let size = self.sizes[p];
        let n = push.edge.inward_normal();
        let bend0 = push.start[1].theta_rad - push.start[0].theta_rad;
        let sign = if p == 0 { 1.0 } else { -1.0 };
        let mut phi = sign * bend0;
        let mut pose = push.start[p];
        let mut overlapped = false;
        let (hh, half_edge) = push.edge.half_extents(size);
        let r = push.pusher_radius_m;
        let c0 = pose.transform_point(push.edge.contact_point(size, push.offset_m));
        let n0 = rotate(pose.theta_rad, n);
        let q0 = [c0[0] - r * n0[0], c0[1] - r * n0[1]];
        let dt = push.duration_s / STRAIGHT_STEPS as f64;
        let speed = velocity_m_s[0].hypot(velocity_m_s[1]);
        let tol = 1e-9 + 1e-6 * hh + 0.1 * speed * dt;
        let t_dir = push.edge.tangent();
        let contact_at = |pp: PlanarPose, t: f64| -> Option<(Contact, f64)> {
            let q = [q0[0] + velocity_m_s[0] * t, q0[1] + velocity_m_s[1] * t];
            let qb = pp.inverse_transform_point(q);
            let foot = [qb[0] + r * n[0], qb[1] + r * n[1]];
            let depth = foot[0] * n[0] + foot[1] * n[1] + hh;
            let u = foot[0] * t_dir[0] + foot[1] * t_dir[1];
            if depth < -tol || u.abs() > half_edge {
                return None;
            }
            Some((
                Contact {
                    point_m: [-hh * n[0] + u * t_dir[0], -hh * n[1] + u * t_dir[1]],
                    normal: n,
                    pusher_velocity_m_s: rotate(-pp.theta_rad, velocity_m_s),
                    mu_pusher,
                },
                depth,
            ))
        };
        let mut force = 0.0;
        let mut time = 0.0;
        for k in 0..STRAIGHT_STEPS {
            let t = k as f64 * dt;
            let Some((c, _)) = contact_at(pose, t) else {
                continue;
            };
            let s1 = self.solve_at(p, sign * phi, &c)?;
            if s1.mode == ContactMode::Separating {
                continue;
            }
            let rel = |s: &PairSolution| s.twists[1 - p].w_rad_s - s.twists[p].w_rad_s;
            let mid = advance(pose, s1.twists[p], 0.5 * dt);
            let phi_mid = sign * self.clamp_bend(sign * (phi + 0.5 * dt * rel(&s1)));
            let s2 = match contact_at(mid, t + 0.5 * dt) {
                Some((c2, _)) => self.solve_at(p, sign * phi_mid, &c2)?,
                None => s1,
            };
            pose = advance(pose, s2.twists[p], dt);
            phi = sign * self.clamp_bend(sign * (phi + dt * rel(&s2)));
            force += s2.force_n[0].hypot(s2.force_n[1]) * dt;
            time += dt;
            if let Some((_, depth)) = contact_at(pose, t + dt) {
                let nw = rotate(pose.theta_rad, n);
                pose.x_m += depth * nw[0];
                pose.y_m += depth * nw[1];
            }
            overlapped |= self.self_overlap(sign * phi, 0.0);
        }
        self.outcome(p, pose, phi, force, time, overlapped)
    }

    /// [`HingedPair::simulate`] of `push` cut short at each of `times_s` (ascending, in
    /// `(0, push.duration_s]`), as one integration: `each(k, outcome)` is called with the
    /// outcome at `times_s[k]`, in order. A [`PusherMotion::BodyNormal`] push is integrated
    /// once, in steps of at most [`BODY_NORMAL_STEP_M`] of travel between the times (the
    /// outcome at `push.duration_s` alone is bit for bit `simulate`'s; at the earlier times it
    /// differs from `simulate` of the shorter push by the integration error, a few
    /// micrometres); a [`PusherMotion::WorldStraight`] push is simulated once per time.
    ///
    /// # Errors
    /// [`HingedPair::check_push`]'s errors, times that are not ascending in
    /// `(0, push.duration_s]`, and the solve's: an error after some outcomes were given means the
    /// later times have none.
    pub fn simulate_times(
        &self,
        push: &PairPush,
        times_s: &[f64],
        each: &mut dyn FnMut(usize, PairOutcome),
    ) -> Result<(), PlannerError> {
        self.check_push(push)?;
        let mut prev = 0.0;
        for &t in times_s {
            if !(t > prev && t <= push.duration_s) {
                return Err(PlannerError::BadParameter {
                    name: "push time, s",
                    value: t,
                    expected: "ascending, in (0, the push's duration]",
                });
            }
            prev = t;
        }
        match push.motion {
            PusherMotion::BodyNormal { speed_m_s } => {
                self.body_normal(push, speed_m_s, times_s, each)
            }
            PusherMotion::WorldStraight { .. } => {
                for (k, &duration_s) in times_s.iter().enumerate() {
                    each(
                        k,
                        self.simulate(&PairPush {
                            duration_s,
                            ..*push
                        })?,
                    );
                }
                Ok(())
            }
        }
    }

    /// RK4 on `(x_p, y_p, theta_p, bend)` of a checked body-normal push, one outcome per time of
    /// `times_s` (checked ascending): each interval between them in the fewest equal steps no
    /// longer than [`BODY_NORMAL_STEP_M`] of travel.
    fn body_normal(
        &self,
        push: &PairPush,
        speed_m_s: f64,
        times_s: &[f64],
        each: &mut dyn FnMut(usize, PairOutcome),
    ) -> Result<(), PlannerError> {
        let p = push.pushed;
        let size = self.sizes[p];
        let n = push.edge.inward_normal();
        let bend0 = push.start[1].theta_rad - push.start[0].theta_rad;
        // The other box's heading relative to the pushed one, unwrapped from the start's.
        let sign = if p == 0 { 1.0 } else { -1.0 };
        let contact = Contact {
            point_m: push.edge.contact_point(size, push.offset_m),
            normal: n,
            pusher_velocity_m_s: [speed_m_s * n[0], speed_m_s * n[1]],
            mu_pusher: 0.0,
        };
        let deriv = |s: [f64; 4]| -> Result<([f64; 4], f64), PlannerError> {
            let sol = self.solve_at(p, self.clamp_bend(sign * s[3]), &contact)?;
            let tw = sol.twists[p];
            let v = rotate(s[2], [tw.vx_m_s, tw.vy_m_s]);
            let wo = sol.twists[1 - p].w_rad_s;
            Ok((
                [v[0], v[1], tw.w_rad_s, wo - tw.w_rad_s],
                sol.force_n[0].hypot(sol.force_n[1]),
            ))
        };
        let add = |s: [f64; 4], k: [f64; 4], c: f64| {
            [
                s[0] + c * k[0],
                s[1] + c * k[1],
                s[2] + c * k[2],
                s[3] + c * k[3],
            ]
        };
        // One RK4 step of length h: the new state (bend not clamped) and the force's integral.
        let rk4 = |s: [f64; 4], h: f64| -> Result<([f64; 4], f64), PlannerError> {
            let (k1, f1) = deriv(s)?;
            let (k2, f2) = deriv(add(s, k1, 0.5 * h))?;
            let (k3, f3) = deriv(add(s, k2, 0.5 * h))?;
            let (k4, f4) = deriv(add(s, k3, h))?;
            let mut n = s;
            for i in 0..4 {
                n[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
            }
            Ok((n, h / 6.0 * (f1 + 2.0 * f2 + 2.0 * f3 + f4)))
        };
        let h_max = BODY_NORMAL_STEP_M / speed_m_s.abs();
        let start = push.start[p];
        let mut s = [start.x_m, start.y_m, start.theta_rad, sign * bend0];
        let mut force = 0.0;
        let mut overlapped = false;
        let mut t0 = 0.0;
        for (k, &t1) in times_s.iter().enumerate() {
            // The fewest steps no longer than h_max (a hair of slack so that a push of a
            // whole number of steps takes that many).
            let steps = (((t1 - t0) / h_max) - 1e-9).ceil().max(1.0);
            let h = (t1 - t0) / steps;
            for _ in 0..steps as usize {
                let (next, f) = rk4(s, h)?;
                // A step that carries the bend past a limit: the lock sets in inside it, a kink
                // a fixed step would cross at first order. Step to the limit (secant on the
                // fraction of the step), then on from there.
                let (b0, b1) = (sign * s[3], sign * next[3]);
                let limit = match self.bend_limits_rad {
                    Some([_, hi]) if b0 < hi - LIMIT_EPS_RAD && b1 > hi => Some(hi),
                    Some([lo, _]) if b0 > lo + LIMIT_EPS_RAD && b1 < lo => Some(lo),
                    _ => None,
                };
                if let Some(limit) = limit {
                    let (mut t_lo, mut b_lo) = (0.0, b0);
                    let (mut t_hi, mut b_hi) = (1.0, b1);
                    let mut at = (s, 0.0, 0.0);
                    for _ in 0..EVENT_ITERATIONS {
                        let tau = (t_lo + (limit - b_lo) / (b_hi - b_lo) * (t_hi - t_lo))
                            .clamp(t_lo, t_hi);
                        let (a, fa) = rk4(s, tau * h)?;
                        let b = sign * a[3];
                        at = (a, tau, fa);
                        if (b - limit).abs() <= EVENT_TOLERANCE_RAD {
                            break;
                        }
                        if (b - limit) * (b1 - b0) < 0.0 {
                            (t_lo, b_lo) = (tau, b);
                        } else {
                            (t_hi, b_hi) = (tau, b);
                        }
                    }
                    let (mut a, tau, fa) = at;
                    a[3] = sign * self.clamp_bend(sign * a[3]);
                    force += fa;
                    overlapped |= self.self_overlap(sign * a[3], 0.0);
                    let (rest, fr) = rk4(a, (1.0 - tau) * h)?;
                    s = rest;
                    force += fr;
                } else {
                    s = next;
                    force += f;
                }
                s[3] = sign * self.clamp_bend(sign * s[3]);
                overlapped |= self.self_overlap(sign * s[3], 0.0);
            }
            let pose = PlanarPose::new(s[0], s[1], s[2]);
            each(k, self.outcome(p, pose, s[3], force, t1, overlapped)?);
            t0 = t1;
        }
        Ok(())
    }

    /// The outcome of a push of box `p` that left it at `pose` with the other box's relative
    /// heading `phi` (the bend times the sign of `p`).
    fn outcome(
        &self,
        p: usize,
        pose: PlanarPose,
        phi: f64,
        force_integral: f64,
        contact_time: f64,
        overlapped: bool,
    ) -> Result<PairOutcome, PlannerError> {
        let sign = if p == 0 { 1.0 } else { -1.0 };
        let bend = sign * phi;
        let other = self.other_pose(p, &pose, bend);
        let mut poses = [pose; 2];
        poses[1 - p] = other;
        if !poses.iter().all(PlanarPose::is_finite) {
            return Err(PlannerError::NoSolution {
                what: "hinged pair push integration left the finite range",
            });
        }
        Ok(PairOutcome {
            poses,
            bend_rad: bend,
            mean_force_n: if contact_time > 0.0 {
                force_integral / contact_time
            } else {
                0.0
            },
            contact_time_s: contact_time,
            overlapped,
        })
    }
}

/// An observed outcome of a pair push: both boxes' poses after it and, when estimated, the mean
/// pusher force.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PairObservation {
    /// Both boxes' poses after the push.
    pub poses: [PlanarPose; 2],
    /// Mean pusher force magnitude, N; `None` without a force estimate.
    pub mean_force_n: Option<f64>,
}

impl PairObservation {
    /// The single-box [`Observation`] of box `i`.
    #[must_use]
    pub fn of_box(&self, i: usize) -> Observation {
        Observation {
            pose: self.poses[i.min(1)],
            mean_force_n: self.mean_force_n,
        }
    }
}

/// A pair's parameter estimate with its uncertainty.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PairEstimate {
    /// The current parameters (the scale is only meaningful once `force_seen`).
    pub params: [Viscous; 2],
    /// `c_i = sqrt(alpha2_i / alpha1_i)`, metres.
    pub c_m: [f64; 2],
    /// One standard deviation of each `c_i`, metres (first order).
    pub c_std_m: [f64; 2],
    /// `alpha1_1 / alpha1_0`: how much the other box resists relative to the first; the
    /// kinematics observe it.
    pub alpha1_ratio: f64,
    /// One standard deviation of `ln(alpha1_1 / alpha1_0)`.
    pub ln_ratio_std: f64,
    /// Whether a force has been observed (else the common scale is the prior's).
    pub force_seen: bool,
    /// Updates applied.
    pub pushes: usize,
}

/// Gauss-Newton iterations per [`PairEkf`] update.
const PAIR_IEKF_ITERATIONS: usize = 6;

/// Central-difference step of the [`PairEkf`] Jacobian, in log-parameters.
const PAIR_JACOBIAN_STEP: f64 = 1e-4;

/// The iterated EKF on `x = (ln alpha1_0, ln alpha2_0, ln alpha1_1, ln alpha2_1)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PairEkf {
    /// The pair's geometry (its `params` are the estimate's).
    pub pair: HingedPair,
    /// The log-parameters.
    pub x: [f64; 4],
    /// Their covariance.
    pub p: [[f64; 4]; 4],
    /// Observation noise (per box pose; the force's relative noise; per-push drift).
    pub noise: Noise,
    /// Updates applied.
    pub pushes: usize,
    /// Whether a force has been observed.
    pub force_seen: bool,
    /// Whether predictions scale each box's damping with its own speed
    /// ([`HingedPair::coulomb_equivalent`], [`SPEED_SCALING_ITERATIONS`] iterations): the
    /// parameters are then those at 1 m/s, `alpha1_i = mu_i W_i`, `alpha2_i = mu_i W_i c_i^2`,
    /// and what is learned is the Coulomb boxes' friction load and `c`. Off by default (the
    /// plain viscous pair, as [`crate::LogEkf`] for one box).
    #[serde(default)]
    pub speed_scaled: bool,
}

/// Iterations of [`HingedPair::coulomb_equivalent`] in a speed-scaled [`PairEkf`].
pub const SPEED_SCALING_ITERATIONS: usize = 4;

impl PairEkf {
    /// Starts from `pair`'s parameters with a log-normal prior of `prior_log_std` on each.
    ///
    /// # Errors
    /// A non-finite or non-positive prior std or noise.
    pub fn new(pair: HingedPair, prior_log_std: f64, noise: Noise) -> Result<Self, PlannerError> {
        for (name, v) in [
            ("prior_log_std", prior_log_std),
            ("noise.position_m", noise.position_m),
            ("noise.angle_rad", noise.angle_rad),
            ("noise.force_rel", noise.force_rel),
        ] {
            positive(v, name)?;
        }
        finite(noise.drift_log, "noise.drift_log")?;
        let v = prior_log_std * prior_log_std;
        let mut p = [[0.0; 4]; 4];
        for (i, row) in p.iter_mut().enumerate() {
            row[i] = v;
        }
        let m = pair.params;
        Ok(Self {
            pair,
            x: [
                m[0].alpha1.ln(),
                m[0].alpha2.ln(),
                m[1].alpha1.ln(),
                m[1].alpha2.ln(),
            ],
            p,
            noise,
            pushes: 0,
            force_seen: false,
            speed_scaled: false,
        })
    }

    /// Starts from `pair`'s parameters with independent log-normal priors on each box's friction
    /// load `alpha1_i` (`load_log_std`) and on its `c_i` (`c_log_std`): `ln alpha2_i = ln alpha1_i
    /// + 2 ln c_i`, so `var ln alpha1_i = s1^2`, `cov(ln alpha1_i, ln alpha2_i) = s1^2`,
    /// `var ln alpha2_i = s1^2 + 4 sc^2`. For a pair whose loads are unknown (their ratio
    /// decides how the pair bends) while each `c` is known to a footprint's guess: one push
    /// then moves the ratio, not the `c`s (which [`PairEkf::new`]'s equal priors let it fit).
    ///
    /// # Errors
    /// As [`PairEkf::new`], for both stds.
    pub fn with_c_prior(
        pair: HingedPair,
        load_log_std: f64,
        c_log_std: f64,
        noise: Noise,
    ) -> Result<Self, PlannerError> {
        for (name, v) in [("load_log_std", load_log_std), ("c_log_std", c_log_std)] {
            positive(v, name)?;
        }
        let mut f = Self::new(pair, load_log_std, noise)?;
        let (s1, sc) = (load_log_std * load_log_std, c_log_std * c_log_std);
        f.p = [[0.0; 4]; 4];
        for b in 0..2 {
            let (i, j) = (2 * b, 2 * b + 1);
            f.p[i][i] = s1;
            f.p[i][j] = s1;
            f.p[j][i] = s1;
            f.p[j][j] = s1 + 4.0 * sc;
        }
        Ok(f)
    }

    /// Starts from the two boxes' single-box filters (what the executor has learned before it
    /// knew of the hinge): their log-parameters and covariances, block-diagonal.
    ///
    /// # Errors
    /// As [`HingedPair::with_params`].
    pub fn from_single(
        pair: &HingedPair,
        singles: [&crate::learner::LogEkf; 2],
    ) -> Result<Self, PlannerError> {
        let x = [
            singles[0].x[0],
            singles[0].x[1],
            singles[1].x[0],
            singles[1].x[1],
        ];
        let mut p = [[0.0; 4]; 4];
        for (b, s) in singles.iter().enumerate() {
            for i in 0..2 {
                for j in 0..2 {
                    p[2 * b + i][2 * b + j] = s.p[i][j];
                }
            }
        }
        let pair = pair.with_params(params_at(x)?)?;
        Ok(Self {
            pair,
            x,
            p,
            noise: singles[0].noise,
            pushes: singles[0].pushes + singles[1].pushes,
            force_seen: singles[0].force_seen || singles[1].force_seen,
            speed_scaled: false,
        })
    }

    /// The pair at the current estimate.
    #[must_use]
    pub fn model(&self) -> HingedPair {
        self.pair
    }

    /// Predicts a push with the current estimate.
    ///
    /// # Errors
    /// As [`HingedPair::simulate`].
    pub fn predict(&self, push: &PairPush) -> Result<PairOutcome, PlannerError> {
        self.model_for(&self.pair, push)?.simulate(push)
    }

    /// The same filter with speed scaling on or off (see [`PairEkf::speed_scaled`]); the
    /// parameters are kept, so start a speed-scaled filter from parameters at 1 m/s.
    #[must_use]
    pub const fn with_speed_scaling(mut self, on: bool) -> Self {
        self.speed_scaled = on;
        self
    }

    /// The viscous pair that predicts `push` from parameters `pair.params`.
    fn model_for(&self, pair: &HingedPair, push: &PairPush) -> Result<HingedPair, PlannerError> {
        if !self.speed_scaled {
            return Ok(*pair);
        }
        let m = pair.params;
        pair.coulomb_equivalent(
            push,
            [m[0].alpha1, m[1].alpha1],
            [m[0].c_m(), m[1].c_m()],
            SPEED_SCALING_ITERATIONS,
        )
    }

    /// The current estimate.
    #[must_use]
    pub fn estimate(&self) -> PairEstimate {
        let m = self.pair.params;
        let var_ln_c = |i: usize| {
            let (a, b) = (2 * i, 2 * i + 1);
            0.25 * (self.p[a][a] + self.p[b][b] - 2.0 * self.p[a][b])
        };
        let c = [m[0].c_m(), m[1].c_m()];
        PairEstimate {
            params: m,
            c_m: c,
            c_std_m: [
                c[0] * var_ln_c(0).max(0.0).sqrt(),
                c[1] * var_ln_c(1).max(0.0).sqrt(),
            ],
            alpha1_ratio: m[1].alpha1 / m[0].alpha1,
            ln_ratio_std: (self.p[0][0] + self.p[2][2] - 2.0 * self.p[0][2])
                .max(0.0)
                .sqrt(),
            force_seen: self.force_seen,
            pushes: self.pushes,
        }
    }

    /// The predicted measurement (both final poses, and the log force when `with_force`).
    fn measure(
        &self,
        x: [f64; 4],
        push: &PairPush,
        with_force: bool,
    ) -> Result<DVector<f64>, PlannerError> {
        let pair = self.pair.with_params(params_at(x)?)?;
        let out = self.model_for(&pair, push)?.simulate(push)?;
        let mut h = vec![];
        for q in out.poses {
            h.extend([q.x_m, q.y_m, q.theta_rad]);
        }
        if with_force {
            h.push(out.mean_force_n.max(1e-12).ln());
        }
        Ok(DVector::from_vec(h))
    }

    /// Learns from the observed outcome of `push` (iterated EKF; on error the filter is
    /// unchanged).
    ///
    /// # Errors
    /// Bad inputs, a non-finite observation or force, a failed solve or an ill-conditioned
    /// update.
    pub fn update(
        &mut self,
        push: &PairPush,
        observed: &PairObservation,
    ) -> Result<(), PlannerError> {
        self.pair.check_push(push)?;
        for q in observed.poses {
            if !q.is_finite() {
                return Err(PlannerError::NotFinite {
                    what: "observed pose",
                });
            }
        }
        if let Some(f) = observed.mean_force_n {
            finite(f, "observed force")?;
            if f <= 0.0 {
                return Err(PlannerError::IllConditioned {
                    what: "observed force is not positive",
                });
            }
        }
        let with_force = observed.mean_force_n.is_some();
        let rows = if with_force { 7 } else { 6 };
        let mut z = DVector::zeros(rows);
        let mut sigma = DVector::zeros(rows);
        for (i, q) in observed.poses.iter().enumerate() {
            z[3 * i] = q.x_m;
            z[3 * i + 1] = q.y_m;
            z[3 * i + 2] = q.theta_rad;
            sigma[3 * i] = self.noise.position_m;
            sigma[3 * i + 1] = self.noise.position_m;
            sigma[3 * i + 2] = self.noise.angle_rad;
        }
        if let Some(f) = observed.mean_force_n {
            z[6] = f.ln();
            sigma[6] = self.noise.force_rel;
        }
        let residual = |h: &DVector<f64>| {
            let mut r = &z - h;
            for i in [2, 5] {
                r[i] = wrap(r[i]);
            }
            r
        };
        let x0 = nalgebra::Vector4::from(self.x);
        let q = self.noise.drift_log * self.noise.drift_log;
        let mut p0 = Matrix4::from_fn(|i, j| self.p[i][j]);
        for i in 0..4 {
            p0[(i, i)] += q;
        }
        let rn = DMatrix::from_diagonal(&sigma.map(|s| s * s));
        let mut xi = x0;
        let mut last = None;
        for _ in 0..PAIR_IEKF_ITERATIONS {
            let xa: [f64; 4] = xi.into();
            let h = self.measure(xa, push, with_force)?;
            let mut jac = DMatrix::zeros(rows, 4);
            for k in 0..4 {
                let mut up = xa;
                let mut dn = xa;
                up[k] += PAIR_JACOBIAN_STEP;
                dn[k] -= PAIR_JACOBIAN_STEP;
                let d = residual(&self.measure(dn, push, with_force)?)
                    - residual(&self.measure(up, push, with_force)?);
                jac.set_column(k, &(d / (2.0 * PAIR_JACOBIAN_STEP)));
            }
            let p0d = DMatrix::from_fn(4, 4, |i, j| p0[(i, j)]);
            let s = &jac * &p0d * jac.transpose() + &rn;
            let s_inv = s.try_inverse().ok_or(PlannerError::IllConditioned {
                what: "pair EKF: singular innovation covariance",
            })?;
            let k = &p0d * jac.transpose() * s_inv;
            let dx0 = DVector::from_fn(4, |i, _| x0[i] - xi[i]);
            let innov = residual(&h) - &jac * dx0;
            let step = &k * innov;
            let next = x0 + nalgebra::Vector4::from_fn(|i, _| step[i]);
            if !next.iter().all(|v| v.is_finite()) {
                return Err(PlannerError::IllConditioned {
                    what: "pair EKF: non-finite update",
                });
            }
            xi = next;
            last = Some((k, jac, p0d));
        }
        let Some((k, jac, p0d)) = last else {
            return Err(PlannerError::IllConditioned {
                what: "pair EKF: no iteration",
            });
        };
        let pn = (DMatrix::identity(4, 4) - &k * &jac) * &p0d;
        // Symmetrise against round-off.
        let mut p = [[0.0; 4]; 4];
        for (i, row) in p.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = 0.5 * (pn[(i, j)] + pn[(j, i)]);
            }
        }
        let x = project_bounds(xi.into(), &p, self.pair.sizes);
        let pair = self.pair.with_params(params_at(x)?)?;
        self.pair = pair;
        self.x = x;
        self.p = p;
        self.pushes += 1;
        self.force_seen |= with_force;
        Ok(())
    }
}

/// The largest `c` a box's friction can have: its half diagonal. `c^2 = alpha2 / alpha1` is the
/// pressure-weighted mean of `r^2` over the footprint for viscous friction (the mean of `r` for
/// Coulomb friction), `r` the distance from the centre, and no point of the footprint is
/// farther than a corner.
#[must_use]
pub fn c_bound_m(size: BoxSize) -> f64 {
    0.5 * size.length_m.hypot(size.width_m)
}

/// The smallest `c` a [`PairEkf`] keeps for a box: half the `c` of uniform pressure over its
/// footprint (`sqrt((l^2 + w^2) / 12)`), which is uniform pressure over the footprint's middle
/// half. This is a prior on flat-bottomed boxes, not a law: a rigid box's pressure may in
/// principle gather at a point. Without it a pair member whose turning the pushes hardly
/// observe drifts to a `c` of millimetres (`hinged-pair` ended with 1.7 mm, `gen-8-6` with
/// 5 um), a box that in the model turns about any push; `gen-8-15`'s planning case with 1.8 mm
/// found no plan in 8500 iterations and plans in 0.2 s with this bound.
#[must_use]
pub fn c_lower_bound_m(size: BoxSize) -> f64 {
    0.5 * (size.length_m.powi(2) + size.width_m.powi(2)).sqrt() / 12f64.sqrt()
}

/// The largest friction load ratio `alpha1_1 / alpha1_0` (and its inverse) a [`PairEkf`]
/// keeps. The task's boxes have box-table friction 0.2 to 0.8 and masses 0.2 to 0.6 kg (the
/// issue's range; `slp gen` draws from it), so `mu W` differs by at most 12 times between two
/// boxes; the viscous equivalent of a pair's push spreads that further with the two boxes'
/// different speeds, hence the margin. Without the bound, a pair whose pushes hardly move one
/// box lets the ratio run away along the direction the pushes do not observe: `gen-8-6`
/// (true ratio 0.29) ended on "no plan" with 1e6, and plans in milliseconds at 20.
pub const PAIR_LOAD_RATIO_BOUND: f64 = 30.0;

/// Log-parameters `x` (`ln alpha1`, `ln alpha2` per box) brought within the pair's bounds:
/// each box's `c` between [`c_lower_bound_m`] and [`c_bound_m`] of its footprint
/// (`2 ln c_min_i <= ln alpha2_i - ln alpha1_i <= 2 ln c_max_i`) and the load ratio within [`PAIR_LOAD_RATIO_BOUND`] either way
/// (`|ln alpha1_1 - ln alpha1_0| <= ln R`). A violated bound is met by projecting the estimate
/// onto it in the metric of the covariance `p` (the constrained Kalman filter's estimate
/// projection: `x - p d (d^T x - b) / (d^T p d)`, `d` the constraint's direction), so the
/// correction is spread over the parameters as their correlation says; the covariance is kept.
/// One projection can break another bound through the correlations, so they are applied in
/// turn until none is exceeded.
fn project_bounds(mut x: [f64; 4], p: &[[f64; 4]; 4], sizes: [BoxSize; 2]) -> [f64; 4] {
    let ln_r = PAIR_LOAD_RATIO_BOUND.ln();
    let hi = |b: usize| 2.0 * c_bound_m(sizes[b]).ln();
    let lo = |b: usize| 2.0 * c_lower_bound_m(sizes[b]).ln();
    // (i, j, b): x[j] - x[i] <= b.
    let bounds = [
        (0, 1, hi(0)),
        (2, 3, hi(1)),
        (1, 0, -lo(0)),
        (3, 2, -lo(1)),
        (0, 2, ln_r),
        (2, 0, ln_r),
    ];
    for _ in 0..8 {
        let mut moved = false;
        for &(i, j, b) in &bounds {
            let excess = (x[j] - x[i]) - b;
            if excess.is_nan() || excess <= 0.0 {
                continue;
            }
            // d = e_j - e_i; p d and d^T p d.
            let pd: [f64; 4] = std::array::from_fn(|r| p[r][j] - p[r][i]);
            let dpd = pd[j] - pd[i];
            if dpd > 1e-12 && pd.iter().all(|v| v.is_finite()) {
                for (xr, pr) in x.iter_mut().zip(pd) {
                    *xr -= pr * excess / dpd;
                }
            } else {
                x[j] -= excess;
            }
            // Exactly on the bound (round-off aside).
            let left = (x[j] - x[i]) - b;
            if left > 0.0 {
                x[j] -= left;
            }
            moved = true;
        }
        if !moved {
            break;
        }
    }
    // Where the projections in turn have not settled: the ratio through `alpha1_1`, then each
    // `c` through its `alpha2` (which the ratio does not involve), so every bound holds (the
    // lower bound is below the upper one for every footprint: 0.29 of the half diagonal).
    if x.iter().all(|v| v.is_finite()) {
        x[2] = x[2].clamp(x[0] - ln_r, x[0] + ln_r);
        for b in 0..2 {
            x[2 * b + 1] = x[2 * b + 1].clamp(x[2 * b] + lo(b), x[2 * b] + hi(b));
        }
    }
    x
}

/// Solves `C R^-1 D^T y = rhs` and returns `(xi, y)` with `xi = R^-1 D^T y` (`rinv` the
/// diagonal of `R^-1`); a row `i` with `pad[i]` is unused (its rows of `C` and `D` are zero and
/// its `rhs` is 0, so `y_i = 0`) and is left out of the system. `None` when the system is
/// singular or the answer is not finite.
///
/// Gaussian elimination with partial pivoting on the (at most 5 x 5) rows in use, on the stack:
/// this is the pair model's inner loop (one or two solves per RK4 stage, about 60 % of a hinged
/// plan's time with nalgebra's general LU).
fn schur(
    rinv: &[f64; 6],
    cr: &[[f64; 6]; 5],
    dr: &[[f64; 6]; 5],
    rhs: [f64; 5],
    pad: [bool; 5],
) -> Option<([f64; 6], [f64; 5])> {
    let mut used = [0usize; 5];
    let mut m = 0;
    for (i, &p) in pad.iter().enumerate() {
        if !p {
            used[m] = i;
            m += 1;
        }
    }
    let used = &used[..m];
    // The augmented system [S | rhs], S = C R^-1 D^T over the rows in use.
    let mut a = [[0.0_f64; 6]; 5];
    for (r, &i) in used.iter().enumerate() {
        let mut ci = [0.0; 6];
        for k in 0..6 {
            ci[k] = cr[i][k] * rinv[k];
        }
        for (c, &j) in used.iter().enumerate() {
            a[r][c] = (0..6).map(|k| ci[k] * dr[j][k]).sum();
        }
        a[r][m] = rhs[i];
    }
    for col in 0..m {
        let mut piv = col;
        for r in col + 1..m {
            if a[r][col].abs() > a[piv][col].abs() {
                piv = r;
            }
        }
        if a[piv][col] == 0.0 {
            return None;
        }
        a.swap(col, piv);
        let inv = 1.0 / a[col][col];
        let pivot = a[col];
        for row in a.iter_mut().take(m).skip(col + 1) {
            let f = row[col] * inv;
            for (x, p) in row[col..=m].iter_mut().zip(&pivot[col..=m]) {
                *x -= f * p;
            }
        }
    }
    let mut z = [0.0; 5];
    for r in (0..m).rev() {
        let tail: f64 = (r + 1..m).map(|c| a[r][c] * z[c]).sum();
        z[r] = (a[r][m] - tail) / a[r][r];
    }
    let mut y = [0.0; 5];
    for (r, &i) in used.iter().enumerate() {
        y[i] = z[r];
    }
    let mut xi = [0.0; 6];
    for (k, x) in xi.iter_mut().enumerate() {
        *x = rinv[k] * (0..5).map(|j| dr[j][k] * y[j]).sum::<f64>();
    }
    (y.iter().all(|v| v.is_finite()) && xi.iter().all(|v| v.is_finite())).then_some((xi, y))
}

fn params_at(x: [f64; 4]) -> Result<[Viscous; 2], PlannerError> {
    Ok([
        Viscous::new(x[0].exp(), x[1].exp())?,
        Viscous::new(x[2].exp(), x[3].exp())?,
    ])
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix5, Vector5};

    /// The padded 5 x 5 system solved by nalgebra's LU, as `schur` did before it was written
    /// out: the reference.
    fn reference(
        rinv: &[f64; 6],
        cr: &[[f64; 6]; 5],
        dr: &[[f64; 6]; 5],
        rhs: [f64; 5],
        pad: [bool; 5],
    ) -> Option<([f64; 6], [f64; 5])> {
        let mut s = Matrix5::<f64>::zeros();
        for i in 0..5 {
            for j in 0..5 {
                s[(i, j)] = (0..6).map(|k| cr[i][k] * rinv[k] * dr[j][k]).sum();
            }
            if pad[i] {
                s[(i, i)] = 1.0;
            }
        }
        let y = s.lu().solve(&Vector5::from(rhs))?;
        let mut xi = [0.0; 6];
        for (k, x) in xi.iter_mut().enumerate() {
            *x = rinv[k] * (0..5).map(|j| dr[j][k] * y[j]).sum::<f64>();
        }
        Some((xi, [y[0], y[1], y[2], y[3], y[4]]))
    }

    /// Random systems of the pair model's shapes (sticking: `C = D`; sliding: `C != D` in one
    /// row; rows 2 and 4 padded or not) agree with nalgebra's LU to 1e-12 relative.
    #[test]
    fn the_small_solve_matches_a_general_lu() {
        let mut seed = 0x5EED_u64;
        let mut u = || {
            seed = seed
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        let mut checked = 0;
        for case in 0..2000 {
            let rinv: [f64; 6] = std::array::from_fn(|_| 10f64.powf(3.0 * u()));
            let mut cr: [[f64; 6]; 5] = std::array::from_fn(|_| std::array::from_fn(|_| u()));
            let mut dr = cr;
            if case % 2 == 1 {
                dr[3] = std::array::from_fn(|_| u());
            }
            let pad = [false, false, case % 3 == 0, false, case % 4 < 2];
            for i in 0..5 {
                if pad[i] {
                    cr[i] = [0.0; 6];
                    dr[i] = [0.0; 6];
                }
            }
            let rhs: [f64; 5] = std::array::from_fn(|i| if pad[i] { 0.0 } else { u() });
            let (Some((xi, y)), Some((xr, yr))) = (
                schur(&rinv, &cr, &dr, rhs, pad),
                reference(&rinv, &cr, &dr, rhs, pad),
            ) else {
                panic!("case {case}: a random system was singular");
            };
            let scale = yr
                .iter()
                .chain(xr.iter())
                .fold(1.0_f64, |m, v| m.max(v.abs()));
            for (a, b) in y.iter().chain(xi.iter()).zip(yr.iter().chain(xr.iter())) {
                assert!(
                    (a - b).abs() <= 1e-12 * scale * 1e3,
                    "case {case}: {a} vs {b}"
                );
            }
            checked += 1;
        }
        assert_eq!(checked, 2000);
    }

    const SIZES: [BoxSize; 2] = [
        BoxSize {
            length_m: 0.08,
            width_m: 0.05,
        },
        BoxSize {
            length_m: 0.06,
            width_m: 0.04,
        },
    ];

    /// `ln alpha1`, `ln alpha2` of a box with load `alpha1` and `c`.
    fn logs(alpha1: f64, c: f64) -> [f64; 2] {
        [alpha1.ln(), (alpha1 * c * c).ln()]
    }

    fn c_of(x: &[f64; 4], b: usize) -> f64 {
        (0.5 * (x[2 * b + 1] - x[2 * b])).exp()
    }

    #[test]
    fn a_c_within_the_footprint_is_left_alone() {
        let p = [
            [0.3, 0.1, 0.0, 0.0],
            [0.1, 0.5, 0.0, 0.0],
            [0.0, 0.0, 0.3, 0.2],
            [0.0, 0.0, 0.2, 0.4],
        ];
        let [a, b] = logs(100.0, 0.9 * c_bound_m(SIZES[0]));
        let [c, d] = logs(300.0, 0.02);
        let x = [a, b, c, d];
        assert_eq!(project_bounds(x, &p, SIZES), x);
    }

    /// A covariance of the four log parameters with every pair correlated (eigenvalues 0.042 to
    /// 1.08).
    const CORRELATED: [[f64; 4]; 4] = [
        [0.35, 0.25, 0.2, 0.1],
        [0.25, 0.55, 0.1, 0.3],
        [0.2, 0.1, 0.35, 0.25],
        [0.1, 0.3, 0.25, 0.55],
    ];

    /// Equal variances, no correlation.
    const UNCORRELATED: [[f64; 4]; 4] = [
        [0.25, 0.0, 0.0, 0.0],
        [0.0, 0.25, 0.0, 0.0],
        [0.0, 0.0, 0.25, 0.0],
        [0.0, 0.0, 0.0, 0.25],
    ];

    /// A `c` beyond the half diagonal ends on it, the correction split between `alpha1` and
    /// `alpha2` as the covariance says (equal variances, no correlation: half each way), the
    /// other box untouched when uncorrelated.
    #[test]
    fn a_c_beyond_the_footprint_is_projected_onto_it() {
        let bound = c_bound_m(SIZES[1]);
        assert!((bound - 0.5 * 0.06_f64.hypot(0.04)).abs() < 1e-15);
        let p = UNCORRELATED;
        let [a, b] = logs(100.0, 0.02);
        let [c, d] = logs(300.0, 6.0 * bound);
        let x = project_bounds([a, b, c, d], &p, SIZES);
        assert_eq!([x[0], x[1]], [a, b]);
        assert!(
            (c_of(&x, 1) - bound).abs() < 1e-12 * bound,
            "{}",
            c_of(&x, 1)
        );
        let excess = (d - c) - 2.0 * bound.ln();
        assert!((x[2] - (c + 0.5 * excess)).abs() < 1e-12);
        assert!((x[3] - (d - 0.5 * excess)).abs() < 1e-12);
    }

    /// Correlated boxes: projecting one moves the other, and the result has both within their
    /// bounds; a degenerate covariance still gives the bound.
    #[test]
    fn correlated_and_degenerate_projections_end_within_the_bounds() {
        let p = CORRELATED;
        let [a, b] = logs(100.0, 4.0 * c_bound_m(SIZES[0]));
        let [c, d] = logs(50.0, 3.0 * c_bound_m(SIZES[1]));
        for cov in [p, [[0.0; 4]; 4]] {
            let x = project_bounds([a, b, c, d], &cov, SIZES);
            for (i, size) in SIZES.iter().enumerate() {
                let bound = c_bound_m(*size);
                assert!(
                    c_of(&x, i) <= bound * (1.0 + 1e-12),
                    "box {i}: {}",
                    c_of(&x, i)
                );
                assert!(c_of(&x, i) > 0.5 * bound, "box {i}: {}", c_of(&x, i));
            }
            assert!(x.iter().all(|v| v.is_finite()));
        }
    }

    /// A `c` below the lower bound ends on it, the correction split as the covariance says;
    /// the bounds are ordered for any footprint.
    #[test]
    fn a_c_below_the_prior_is_projected_onto_it() {
        for s in [SIZES[0], SIZES[1], BoxSize::new(0.3, 0.001)] {
            assert!(c_lower_bound_m(s) < 0.3 * c_bound_m(s));
        }
        let lo = c_lower_bound_m(SIZES[0]);
        assert!(
            (lo - 0.5 * (0.08_f64.powi(2) + 0.05_f64.powi(2)).sqrt() / 12f64.sqrt()).abs() < 1e-15
        );
        let p = UNCORRELATED;
        // (Both loads alike: the ratio's bound stays out of it.)
        let [a, b] = logs(100.0, 1e-3);
        let [c, d] = logs(100.0, 0.02);
        let x = project_bounds([a, b, c, d], &p, SIZES);
        assert!((c_of(&x, 0) - lo).abs() < 1e-12 * lo, "{}", c_of(&x, 0));
        let short = 2.0 * lo.ln() - (b - a);
        assert!((x[0] - (a - 0.5 * short)).abs() < 1e-12);
        assert!((x[1] - (b + 0.5 * short)).abs() < 1e-12);
        assert_eq!([x[2], x[3]], [c, d]);
    }

    /// A load ratio beyond the bound, either way, ends on it; with a correlated covariance the
    /// `c`s stay within their bounds too, and a ratio within the bound is left alone.
    #[test]
    fn a_runaway_load_ratio_is_projected_onto_its_bound() {
        let p = CORRELATED;
        let c = 0.9 * c_bound_m(SIZES[0]).min(c_bound_m(SIZES[1]));
        let ratio = |x: &[f64; 4]| (x[2] - x[0]).exp();
        for (r, want) in [
            (1e6, PAIR_LOAD_RATIO_BOUND),
            (1e-6, 1.0 / PAIR_LOAD_RATIO_BOUND),
        ] {
            for cov in [p, [[0.0; 4]; 4]] {
                let [a, b] = logs(0.2, c);
                let [e, d] = logs(0.2 * r, c);
                let x = project_bounds([a, b, e, d], &cov, SIZES);
                assert!((ratio(&x) / want - 1.0).abs() < 1e-9, "{r}: {}", ratio(&x));
                for (i, size) in SIZES.iter().enumerate() {
                    assert!(c_of(&x, i) <= c_bound_m(*size) * (1.0 + 1e-12), "box {i}");
                }
            }
        }
        let [a, b] = logs(100.0, c);
        let [e, d] = logs(100.0 * 0.5 * PAIR_LOAD_RATIO_BOUND, c);
        assert_eq!(project_bounds([a, b, e, d], &p, SIZES), [a, b, e, d]);
    }

    /// Observations of a pair whose second box turns as no box of its footprint can (`c` six
    /// times its half diagonal: hardly at all): the filter's `c` for it goes up to the bound and
    /// no farther.
    #[test]
    fn the_pair_filter_never_learns_a_c_beyond_the_footprint() {
        let anchors = [[0.045, 0.0], [-0.035, 0.0]];
        let v = |alpha1: f64, c: f64| Viscous::new(alpha1, alpha1 * c * c).expect("viscous");
        let truth = HingedPair::new(
            SIZES,
            anchors,
            [v(100.0, 0.025), v(100.0, 6.0 * c_bound_m(SIZES[1]))],
        )
        .expect("pair");
        let guess =
            HingedPair::new(SIZES, anchors, [v(100.0, 0.025), v(100.0, 0.02)]).expect("pair");
        let mut f = PairEkf::with_c_prior(guess, 1.0, 0.25, Noise::default()).expect("filter");
        let start = [
            PlanarPose::new(0.4, 0.0, 0.0),
            PlanarPose::new(0.48, 0.0, 0.3),
        ];
        let start = [start[0], truth.other_pose(0, &start[0], 0.3)];
        let bound = c_bound_m(SIZES[1]);
        let mut highest: f64 = 0.0;
        for (k, (edge, offset_m)) in [
            (Edge::NegY, 0.02),
            (Edge::PosY, -0.02),
            (Edge::NegY, 0.03),
            (Edge::NegX, 0.01),
        ]
        .into_iter()
        .enumerate()
        {
            let push = PairPush {
                start,
                pushed: 0,
                edge,
                offset_m,
                motion: PusherMotion::BodyNormal { speed_m_s: 0.02 },
                duration_s: 1.5,
                pusher_radius_m: 0.015,
            };
            let seen = truth.simulate(&push).expect("truth");
            f.update(
                &push,
                &PairObservation {
                    poses: seen.poses,
                    mean_force_n: None,
                },
            )
            .unwrap_or_else(|e| panic!("update {k}: {e}"));
            let c = f.estimate().c_m[1];
            assert!(c <= bound * (1.0 + 1e-9), "push {k}: c {c} beyond {bound}");
            highest = highest.max(c);
        }
        // It did learn that the box resists turning: c went up from its 20 mm guess.
        assert!(highest > 0.9 * bound, "highest c {highest}, bound {bound}");
    }

    #[test]
    fn a_singular_system_is_none() {
        let rinv = [1.0; 6];
        let row = [1.0, 2.0, 0.0, 0.0, 0.0, 0.0];
        let cr = [row, row, [0.0; 6], [0.0; 6], [0.0; 6]];
        let pad = [false, false, true, true, true];
        assert!(schur(&rinv, &cr, &cr, [1.0, 1.0, 0.0, 0.0, 0.0], pad).is_none());
        let nan = [f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0];
        let cr = [
            nan,
            [0.0, 1.0, 0.0, 0.0, 0.0, 0.0],
            [0.0; 6],
            [0.0; 6],
            [0.0; 6],
        ];
        assert!(schur(&rinv, &cr, &cr, [1.0, 1.0, 0.0, 0.0, 0.0], pad).is_none());
    }
}
