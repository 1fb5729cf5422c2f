//! The pair's vocabulary: the articulated pose, bend limits, the pair and its pushes and
//! outcomes, and building a pair.

use serde::{Deserialize, Serialize};
use slp_hal::PlanarPose;
pub(super) use slp_hal::math::wrap_angle as wrap;

use crate::error::{PlannerError, finite};
use crate::push::{BoxSize, ContactMode, Edge, Push, PusherMotion, Twist};
use crate::viscous::Viscous;

/// How far apart the anchor's images in the two boxes may be in a push's start poses, metres
/// (the scenario format's hinge tolerance).
pub const ANCHOR_TOLERANCE_M: f64 = 0.002;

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
    /// them (with them the built-in `hinged-pair` loses a box; `docs/planner-notes.md`); it narrows
    /// the limits instead.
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
}
