//! The RRT push planner over the 3N configuration space (paper section IV-A).
//!
//! A node is a whole configuration (x, y, theta of every box). Each expansion moves ONE box with
//! one push primitive (box, edge, offset along the edge, duration) predicted by that box's
//! [`MotionModel`] with [`PusherMotion::BodyNormal`]; all other boxes stay put. An expansion is
//! either a greedy goal step (probability [`RrtConfig::goal_bias`]: from the node closest to the
//! goal, the box farthest from its goal is steered toward it, then the next farthest...) or a
//! step toward a random configuration (a random box of the nearest node is steered toward its
//! pose in the sample).
//!
//! What the paper leaves implicit, as built here:
//! - **Metric**: per box `d = sqrt(dx^2 + dy^2 + (w dtheta)^2)`, `dtheta` modulo the footprint's
//!   symmetry period ([`symmetry_period`]), `w` = [`RrtConfig::angle_weight_m_per_rad`]; a
//!   configuration's distance is the root of the sum of squares over boxes.
//! - **Goal**: every box within [`RrtConfig::goal_fraction`] of [`Problem::tolerance`] (both
//!   position and angle), so execution has margin.
//! - **Collisions**: the exact rectangle test of [`crate::geometry`] at the push's sampled
//!   instants with [`RrtConfig::clearance_m`] between boxes (at most half the goal gap of a
//!   pair, so goals closer than the clearance stay reachable; pairs already closer than that may
//!   move but not come closer, and boxes in contact may press 2 mm into each other: see
//!   [`start_overlap_allowance_m`] for touching boxes at the start), boxes at least [`RrtConfig::table_margin_m`] inside the table,
//!   the pusher's approach disc and swept path (radius plus clearance) clear of every other box,
//!   and [`Reach::reachable`] on the whole pusher path.
//! - **Durations** (our deviation from the paper's constant duration): every primitive is tried
//!   with [`RrtConfig::push_duration_s`], a longer one ([`RrtConfig::long_push_factor`]) and
//!   shorter ones ([`RrtConfig::durations_s`]; by default 4 s, 2 s, 0.5 s and 0.125 s: 8 cm,
//!   4 cm, 1 cm and 2.5 mm of pusher travel). With only long pushes, landing within a few
//!   millimetres of a goal is luck: with two levels (4 and 1 cm) 45 of 100 seeds of the
//!   three-box scenario got stuck a few mm from the goal, with three none did. The 8 cm push is
//!   for far goals: a hinged pair 0.5-0.6 m from its goal took 41 pushes (median of 4 seeds,
//!   `slp bench plan` on `slp gen --seed 8 --hinges 1` scenario 11) with 4 cm as the longest
//!   and 29 with 8 cm. Over those 30 generated scenarios the runs went from 23 to 27
//!   successes (the other 3 mostly on "no plan" near the goal; `docs/planner-notes.md`). Scaling
//!   the three levels up instead (8, 2 and 0.5 cm) gave 22: seven runs ended on "no plan" with
//!   the tree's closest configuration 0.009-0.018 from the goal in the planner's metric.
//!
//! Deterministic: the only randomness is a SplitMix64 stream from [`RrtConfig::seed`], there is
//! no wall clock, so the same inputs and seed give the same plan on every platform.

use std::cell::Cell;

use serde::{Deserialize, Serialize};
use slp_hal::PlanarPose;
use slp_hal::math::{SplitMix64, wrap_angle};

use crate::error::PlannerError;
use crate::geometry::{
    Footprint, axis_gap, disc_overlaps, overlap, path_overlaps, separation, table_excess,
};
use crate::hinged::{ANCHOR_TOLERANCE_M, PairPush};
use crate::learner::Observation;
use crate::model::{LearnedViscous, MotionModel, Prediction};
use crate::problem::{
    Hinge, Plan, PlanStats, PlanStep, Problem, Reach, angle_error, symmetry_period,
};
use crate::push::{BoxSize, Edge, Push, PusherMotion, simulate};
use crate::viscous::Viscous;

/// [`RrtConfig::long_push_factor`] of a stored configuration that has none: no long push.
fn no_long_push() -> f64 {
    1.0
}

/// Tuning of the planner. Every field is plain data, so a configuration can be stored with a
/// report and replayed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RrtConfig {
    /// Seed of the planner's random stream.
    pub seed: u64,
    /// Budget of expansion attempts (deterministic; no wall clock).
    pub max_iterations: u64,
    /// Probability of a greedy goal step per iteration.
    pub goal_bias: f64,
    /// Normal speed of the push point during a push, m/s.
    pub push_speed_m_s: f64,
    /// The paper's constant push duration, s.
    pub push_duration_s: f64,
    /// `w` of the metric `sqrt(dx^2 + dy^2 + (w dtheta)^2)`, metres per radian.
    pub angle_weight_m_per_rad: f64,
    /// Margin between boxes, and around the pusher, m.
    pub clearance_m: f64,
    /// Margin between a box and the table's edge, m.
    pub table_margin_m: f64,
    /// Each shorter push's duration as a fraction of the previous one (our deviation from the
    /// paper: see the module doc).
    pub short_push_fraction: f64,
    /// How many durations each primitive is tried with: `push_duration_s` times
    /// `short_push_fraction^k` for `k < duration_levels` (1: the paper's constant duration
    /// only; at most 4, or 3 with a long push).
    pub duration_levels: u32,
    /// A longer push tried before those, `long_push_factor` times `push_duration_s`; 1 (or
    /// less): none. A stored configuration without the field has none (as planned before it
    /// existed).
    #[serde(default = "no_long_push")]
    pub long_push_factor: f64,
    /// Push offsets tried per edge, evenly spaced over `[-max, max]` of the half edge (1: the
    /// midpoint only).
    pub offsets_per_edge: u32,
    /// The largest offset tried, as a fraction of the half edge.
    pub max_offset_fraction: f64,
    /// The plan's goal tolerance as a fraction of the problem's (both position and angle).
    pub goal_fraction: f64,
    /// Largest spacing of the sampled instants of a push (box poses and pusher path), m of
    /// pusher travel.
    pub path_step_m: f64,
    /// Least depth of a pushed box along the push, m ([`shallow_face`]): a face whose depth is
    /// under it is not pushed while the box has a deeper one (a shallow box pushed at its
    /// pusher's height tips over). 0 (the default, and a stored configuration without the
    /// field): every face is pushed. The executor plans again without it when it finds no
    /// plan with it.
    #[serde(default)]
    pub min_push_depth_m: f64,
}

impl Default for RrtConfig {
    fn default() -> Self {
        Self {
            seed: 1,
            max_iterations: 20_000,
            goal_bias: 0.5,
            push_speed_m_s: 0.02,
            push_duration_s: 2.0,
            angle_weight_m_per_rad: 0.1,
            clearance_m: 0.01,
            table_margin_m: 0.005,
            short_push_fraction: 0.25,
            duration_levels: 3,
            long_push_factor: 2.0,
            offsets_per_edge: 5,
            max_offset_fraction: 0.6,
            goal_fraction: 0.5,
            path_step_m: 0.01,
            min_push_depth_m: 0.0,
        }
    }
}

impl RrtConfig {
    /// The durations every primitive is tried with, longest first, and how many there are.
    #[must_use]
    pub fn durations_s(&self) -> ([f64; 4], usize) {
        let f = self.short_push_fraction;
        let long = self.long_push_factor > 1.0;
        let most = if long { 3 } else { 4 };
        let levels = if f > 0.0 && f < 1.0 {
            (self.duration_levels as usize).clamp(1, most)
        } else {
            1
        };
        let mut d = [0.0; 4];
        let first = usize::from(long);
        if long {
            d[0] = self.push_duration_s * self.long_push_factor;
        }
        let mut t = self.push_duration_s;
        for v in d.iter_mut().skip(first).take(levels) {
            *v = t;
            t *= f;
        }
        (d, first + levels)
    }

    /// The offset of primitive `k` (of [`RrtConfig::offsets_per_edge`]) on an edge of half
    /// length `half_edge_m`.
    #[must_use]
    pub fn offset_m(&self, k: u32, half_edge_m: f64) -> f64 {
        let n = self.offsets_per_edge.max(1);
        if n == 1 {
            return 0.0;
        }
        let s = 2.0 * f64::from(k) / f64::from(n - 1) - 1.0;
        half_edge_m * self.max_offset_fraction * s
    }

    fn check(&self) -> Result<(), PlanError> {
        let bad = |what: &str| {
            Err(PlanError::BadConfig {
                what: what.to_owned(),
            })
        };
        let pos = |v: f64| v.is_finite() && v > 0.0;
        let nonneg = |v: f64| v.is_finite() && v >= 0.0;
        if !(self.goal_bias.is_finite() && (0.0..=1.0).contains(&self.goal_bias)) {
            return bad("goal_bias must be in [0, 1]");
        }
        if !pos(self.push_speed_m_s) || !pos(self.push_duration_s) {
            return bad("push_speed_m_s and push_duration_s must be positive");
        }
        if !nonneg(self.angle_weight_m_per_rad)
            || !nonneg(self.clearance_m)
            || !nonneg(self.table_margin_m)
            || !nonneg(self.short_push_fraction)
            || !nonneg(self.long_push_factor)
        {
            return bad(
                "angle weight, clearance, table margin, short push fraction and long push factor must be >= 0",
            );
        }
        if !(self.max_offset_fraction.is_finite()
            && (0.0..=1.0).contains(&self.max_offset_fraction))
        {
            return bad("max_offset_fraction must be in [0, 1]");
        }
        if !(pos(self.goal_fraction) && self.goal_fraction <= 1.0) {
            return bad("goal_fraction must be in (0, 1]");
        }
        if !nonneg(self.min_push_depth_m) {
            return bad("min_push_depth_m must be >= 0");
        }
        if !pos(self.path_step_m) {
            return bad("path_step_m must be positive");
        }
        Ok(())
    }
}

/// Why no plan came out.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PlanError {
    /// The problem's vectors (and the models) do not have one entry per box.
    #[error(
        "bad problem: {sizes} sizes, {start} start poses, {goal} goal poses and {models} models (one per box each)"
    )]
    Lengths {
        /// Footprints given.
        sizes: usize,
        /// Start poses given.
        start: usize,
        /// Goal poses given.
        goal: usize,
        /// Motion models given.
        models: usize,
    },
    /// A value of the problem is out of range (NaN, a degenerate box, a non-positive
    /// tolerance...).
    #[error("bad problem: {what}")]
    BadProblem {
        /// What and where.
        what: String,
    },
    /// A planner setting is out of range.
    #[error("bad planner configuration: {what}")]
    BadConfig {
        /// Which setting.
        what: String,
    },
    /// The start configuration is not a valid one (a box off the table, boxes overlapping).
    #[error("invalid start: {reason}")]
    StartInvalid {
        /// The first violation.
        reason: String,
    },
    /// The goal configuration is not a valid one.
    #[error("invalid goal: {reason}")]
    GoalInvalid {
        /// The first violation.
        reason: String,
    },
    /// The budget ran out.
    #[error(
        "no plan within {iterations} iterations ({nodes} nodes, {propagations} model calls; the closest configuration is {closest_m:.4} from the goal in the planner's metric)"
    )]
    NoPlan {
        /// Iterations spent.
        iterations: u64,
        /// Nodes in the tree.
        nodes: u64,
        /// Model calls.
        propagations: u64,
        /// Distance of the closest node to the goal (metric of [`RrtConfig`]).
        closest_m: f64,
    },
    /// The caller's stop predicate asked the planner to give up ([`plan_hinged_until`]).
    #[error("stopped after {iterations} iterations")]
    Stopped {
        /// Iterations spent.
        iterations: u64,
    },
    /// The motion model of a box failed on every push tried.
    #[error("the motion model of box {box_id} failed: {source}")]
    Model {
        /// Which box.
        box_id: usize,
        /// Its first error.
        source: PlannerError,
    },
}

/// A viscous model frozen for one planning run: one [`Viscous`] per (edge, offset) primitive,
/// so a prediction is one contact solve and an SE(2) exponential (about 70 ns) however the
/// learner shapes `c` over the offsets. Use [`PlanningModel::snapshot`] of a
/// [`LearnedViscous`] (its [`crate::CProfile`] evaluated once per primitive instead of once
/// per prediction) or [`PlanningModel::fixed`] for known parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanningModel {
    fallback: Viscous,
    table: Vec<(Edge, f64, Viscous)>,
}

impl PlanningModel {
    /// The same viscous model for every push.
    #[must_use]
    pub fn fixed(model: Viscous) -> Self {
        Self {
            fallback: model,
            table: Vec::new(),
        }
    }

    /// The learner's current model for every primitive the planner tries on a box of `size`
    /// with `cfg` (pushes at other offsets fall back to the learner's reference model).
    ///
    /// # Errors
    /// As [`LearnedViscous::model_for`].
    pub fn snapshot(
        learner: &LearnedViscous,
        size: BoxSize,
        cfg: &RrtConfig,
    ) -> Result<Self, PlannerError> {
        let mut table = Vec::with_capacity(4 * cfg.offsets_per_edge.max(1) as usize);
        for edge in Edge::ALL {
            let (_, half_edge) = edge.half_extents(size);
            for k in 0..cfg.offsets_per_edge.max(1) {
                let offset_m = cfg.offset_m(k, half_edge);
                let push = Push {
                    start: PlanarPose::new(0.0, 0.0, 0.0),
                    size,
                    edge,
                    offset_m,
                    motion: PusherMotion::BodyNormal {
                        speed_m_s: cfg.push_speed_m_s,
                    },
                    duration_s: cfg.push_duration_s,
                    pusher_radius_m: 0.0,
                };
                table.push((edge, offset_m, learner.model_for(&push)?));
            }
        }
        Ok(Self {
            fallback: learner.model(),
            table,
        })
    }

    /// A model from per-primitive viscous models `(edge, offset, model)` (matched exactly, as
    /// [`PlanningModel::snapshot`]'s) and `fallback` for every other push: how a learner that
    /// is not a [`LearnedViscous`] hands the planner the viscous models it is equivalent to.
    #[must_use]
    pub fn from_table(fallback: Viscous, table: Vec<(Edge, f64, Viscous)>) -> Self {
        Self { fallback, table }
    }

    /// The viscous model used for `push`.
    #[must_use]
    pub fn model_for(&self, push: &Push) -> Viscous {
        self.table
            .iter()
            .find(|(e, u, _)| *e == push.edge && *u == push.offset_m)
            .map_or(self.fallback, |(_, _, v)| *v)
    }
}

impl MotionModel for PlanningModel {
    fn predict(&self, push: &Push) -> Result<Prediction, PlannerError> {
        Ok(Prediction {
            outcome: simulate(&self.model_for(push), push)?,
            pose_std: None,
        })
    }

    /// A frozen model does not learn: checks the inputs and returns.
    fn update(&mut self, push: &Push, observed: &Observation) -> Result<(), PlannerError> {
        push.check()?;
        if observed.pose.is_finite() {
            Ok(())
        } else {
            Err(PlannerError::NotFinite {
                what: "observed pose",
            })
        }
    }
}

/// Per-problem constants of the checks: footprints, symmetry periods, clearances per pair.
struct Ctx<'a> {
    problem: &'a Problem,
    cfg: &'a RrtConfig,
    /// The known hinges.
    hinges: &'a [Hinge],
    /// Per box: `(hinge index, its index in the pair)` for a hinged box.
    member: Vec<Option<(usize, usize)>>,
    periods: Vec<f64>,
    /// Required clearance of pair (i, j), `n * i + j`.
    clear: Vec<f64>,
    /// Table margin per box.
    margin: Vec<f64>,
    /// The first model error seen (a box whose model fails on every push cannot be planned).
    first_error: Cell<Option<(usize, PlannerError)>>,
    /// Whether any prediction succeeded.
    predicted: Cell<bool>,
}

impl<'a> Ctx<'a> {
    fn new(problem: &'a Problem, cfg: &'a RrtConfig, hinges: &'a [Hinge]) -> Self {
        let n = problem.sizes.len();
        let fp = |i: usize| Footprint::new(problem.goal[i], problem.sizes[i]);
        let mut clear = vec![0.0; n * n];
        for i in 0..n {
            for j in 0..n {
                if i != j {
                    clear[n * i + j] = cfg.clearance_m.min(0.5 * separation(&fp(i), &fp(j)));
                }
            }
        }
        let margin = (0..n)
            .map(|i| {
                cfg.table_margin_m
                    .min(-0.5 * table_excess(&fp(i), &problem.table))
                    .max(0.0)
            })
            .collect();
        Self {
            problem,
            cfg,
            hinges,
            member: members(n, hinges),
            periods: problem.sizes.iter().map(|s| symmetry_period(*s)).collect(),
            clear,
            margin,
            first_error: Cell::new(None),
            predicted: Cell::new(false),
        }
    }

    fn n(&self) -> usize {
        self.problem.sizes.len()
    }

    /// The box hinged to box `i`, if any.
    fn partner(&self, i: usize) -> Option<usize> {
        self.member
            .get(i)
            .copied()
            .flatten()
            .map(|(h, m)| self.hinges[h].boxes[1 - m])
    }

    /// The metric's squared distance of box `i`'s poses.
    fn d2(&self, i: usize, a: &PlanarPose, b: &PlanarPose) -> f64 {
        let dx = a.x_m - b.x_m;
        let dy = a.y_m - b.y_m;
        let da = self.cfg.angle_weight_m_per_rad
            * angle_error(a.theta_rad, b.theta_rad, self.periods[i]);
        dx * dx + dy * dy + da * da
    }

    fn config_d2(&self, a: &[PlanarPose], b: &[PlanarPose]) -> f64 {
        (0..self.n()).map(|i| self.d2(i, &a[i], &b[i])).sum()
    }

    /// Whether box `i` at `pose` is within the plan's goal tolerance.
    fn at_goal(&self, i: usize, pose: &PlanarPose) -> bool {
        let g = &self.problem.goal[i];
        let f = self.cfg.goal_fraction;
        let t = &self.problem.tolerance;
        (pose.x_m - g.x_m).hypot(pose.y_m - g.y_m) <= f * t.position_m
            && angle_error(pose.theta_rad, g.theta_rad, self.periods[i]) <= f * t.angle_rad
    }

    /// Whether moving box `i` from `config` along `poses` (its sampled poses during the push,
    /// the last one final) with the pusher on `path` is valid.
    fn valid_push(
        &self,
        config: &[PlanarPose],
        i: usize,
        poses: &[PlanarPose],
        path: &[[f64; 2]],
    ) -> bool {
        let size = self.problem.sizes[i];
        let table = &self.problem.table;
        let Some(last) = poses.last() else {
            return false;
        };
        let parent_fp = Footprint::new(config[i], size);
        let excess = table_excess(&Footprint::new(*last, size), table);
        if excess > (-self.margin[i]).max(table_excess(&parent_fp, table)) {
            return false;
        }
        let n = self.n();
        let r = self.problem.pusher_radius_m + self.cfg.clearance_m;
        for j in (0..n).filter(|&j| j != i) {
            let other = Footprint::new(config[j], self.problem.sizes[j]);
            if disc_overlaps(path[0], r, &other) || path_overlaps(path, r, &other) {
                return false;
            }
            let clear = self.clear[n * i + j];
            let mut parent: Option<f64> = None;
            for p in poses {
                let fp = Footprint::new(*p, size);
                if !overlap(&fp, &other, clear) {
                    continue;
                }
                let before = *parent.get_or_insert_with(|| signed_separation(&parent_fp, &other));
                let now = signed_separation(&fp, &other);
                let floor = start_overlap_allowance_m(size, self.problem.sizes[j]);
                if comes_too_close(before, now, clear, floor) {
                    return false;
                }
            }
        }
        true
    }
}

/// Slack of the check of a pair's plan bends, rad.
const PLAN_BEND_EPS_RAD: f64 = 1e-6;

impl Ctx<'_> {
    /// Whether pushing member `m` of hinge `h` from `config`, both members along `traj` (their
    /// sampled poses, the last final) with the pusher on `path` (one point per sample), is
    /// valid: both members on the table as for one box, never overlapping each other, the
    /// pusher clear of the partner, and the other boxes as in [`Ctx::valid_push`] for each
    /// member (the pair's own members are not kept apart by the clearance).
    fn valid_pair_push(
        &self,
        config: &[PlanarPose],
        h: usize,
        m: usize,
        traj: &[[PlanarPose; 2]],
        path: &[[f64; 2]],
    ) -> bool {
        let hinge = &self.hinges[h];
        let ids = hinge.boxes;
        let sizes = hinge.pair.sizes;
        let table = &self.problem.table;
        let Some(last) = traj.last() else {
            return false;
        };
        if traj.len() != path.len() {
            return false;
        }
        for q in 0..2 {
            let i = ids[q];
            let parent_fp = Footprint::new(config[i], sizes[q]);
            let excess = table_excess(&Footprint::new(last[q], sizes[q]), table);
            if excess > (-self.margin[i]).max(table_excess(&parent_fp, table)) {
                return false;
            }
        }
        // Bends within the plan's bends, if the pair has them (or the start's side of them: a
        // start outside may only come back); the limits are the model's own lock.
        if let (Some([lo, hi]), Some(first)) = (hinge.pair.plan_bends_rad, traj.first()) {
            let mid = 0.5 * (lo + hi);
            let bend =
                |q: &[PlanarPose; 2]| mid + wrap_angle(q[1].theta_rad - q[0].theta_rad - mid);
            let b0 = bend(first);
            let (lo, hi) = (
                lo.min(b0) - PLAN_BEND_EPS_RAD,
                hi.max(b0) + PLAN_BEND_EPS_RAD,
            );
            if traj.iter().any(|q| !(lo..=hi).contains(&bend(q))) {
                return false;
            }
        }
        let radius = self.problem.pusher_radius_m;
        for (poses, p) in traj.iter().zip(path) {
            let a = Footprint::new(poses[0], sizes[0]);
            let b = Footprint::new(poses[1], sizes[1]);
            if overlap(&a, &b, 0.0) {
                return false;
            }
            let partner = if m == 0 { &b } else { &a };
            if disc_overlaps(*p, radius, partner) {
                return false;
            }
        }
        if path_overlaps(
            path,
            radius,
            &Footprint::new(config[ids[1 - m]], sizes[1 - m]),
        ) {
            return false;
        }
        let n = self.n();
        let r = radius + self.cfg.clearance_m;
        for j in (0..n).filter(|&j| !ids.contains(&j)) {
            let other = Footprint::new(config[j], self.problem.sizes[j]);
            if disc_overlaps(path[0], r, &other) || path_overlaps(path, r, &other) {
                return false;
            }
            for q in 0..2 {
                let i = ids[q];
                let parent_fp = Footprint::new(config[i], sizes[q]);
                let clear = self.clear[n * i + j];
                let mut parent: Option<f64> = None;
                for poses in traj {
                    let fp = Footprint::new(poses[q], sizes[q]);
                    if !overlap(&fp, &other, clear) {
                        continue;
                    }
                    let before =
                        *parent.get_or_insert_with(|| signed_separation(&parent_fp, &other));
                    let now = signed_separation(&fp, &other);
                    let floor = start_overlap_allowance_m(sizes[q], self.problem.sizes[j]);
                    if comes_too_close(before, now, clear, floor) {
                        return false;
                    }
                }
            }
        }
        true
    }
}

/// Per box of `n`: `(hinge index, index in the pair)` (the first hinge naming it).
fn members(n: usize, hinges: &[Hinge]) -> Vec<Option<(usize, usize)>> {
    let mut member = vec![None; n];
    for (h, hinge) in hinges.iter().enumerate() {
        for (m, &b) in hinge.boxes.iter().enumerate() {
            if let Some(slot) = member.get_mut(b) {
                slot.get_or_insert((h, m));
            }
        }
    }
    member
}

/// The pair's start poses for a push of member `m` from `config`: member `m` where it is, the
/// partner rebuilt from it and the observed bend (clamped into the bend limits), so the anchor's
/// two images coincide whatever the camera's noise.
pub(crate) fn pair_start(hinge: &Hinge, config: &[PlanarPose], m: usize) -> ([PlanarPose; 2], f64) {
    let ids = hinge.boxes;
    let mut bend = wrap_angle(config[ids[1]].theta_rad - config[ids[0]].theta_rad);
    if let Some([lo, hi]) = hinge.pair.bend_limits_rad {
        let mid = 0.5 * (lo + hi);
        bend = (mid + wrap_angle(bend - mid)).clamp(lo, hi);
    }
    let mut start = [config[ids[0]], config[ids[1]]];
    start[1 - m] = hinge.pair.other_pose(m, &config[ids[m]], bend);
    (start, bend)
}

/// Whether pushing `edge` of a box of `size` is refused by [`RrtConfig::min_push_depth_m`]:
/// the box's depth along that push is under `min_depth_m` and its other depth is greater (a
/// box with no face deep enough is pushed on its deepest ones).
///
/// Why depth: a box sliding under a push at height `z_p` carries the table's friction,
/// `mu m g`, against a force whose moment about the box's leading bottom edge is `mu m g z_p`;
/// its weight holds it down with `m g x`, `x` the distance from its centre to that edge of its
/// supports (half the depth for a box standing on its whole bottom, less on a warped one). It
/// tips when `mu z_p > x`, whatever its mass or height.
#[must_use]
pub fn shallow_face(edge: Edge, size: BoxSize, min_depth_m: f64) -> bool {
    let (half_depth, half_edge) = edge.half_extents(size);
    2.0 * half_depth < min_depth_m && half_depth < half_edge
}

/// Boxes closer than this are in contact (touching, or seen overlapping), m.
const CONTACT_M: f64 = 0.001;

/// How much further a box in contact with another may press into it during a push, m. The
/// models know no contact between boxes, and any turn of a box pushed along a flat neighbour
/// brings one of its corners closer; a real neighbour is nudged by that much and the next
/// observation shows it.
const CONTACT_SLACK_M: f64 = 0.002;

/// Whether a box that came within `clear` of another during a push (signed separation `now`,
/// `before` at the push's start) broke the collision rule. A pair farther apart than the
/// clearance may not come within it; a pair already closer may move but not come closer,
/// except that boxes in contact ([`CONTACT_M`]) may press [`CONTACT_SLACK_M`] further into each
/// other, never deeper than `floor_m` ([`start_overlap_allowance_m`] of the pair).
fn comes_too_close(before: f64, now: f64, clear: f64, floor_m: f64) -> bool {
    if before < CONTACT_M {
        let lowest = (before - CONTACT_SLACK_M).max(-floor_m).min(before);
        return now < lowest;
    }
    now < before.min(clear) || (now <= 0.0 && before > 0.0)
}

/// The distance of two footprints, or minus their overlap depth along the best separating
/// axis when they overlap.
fn signed_separation(a: &Footprint, b: &Footprint) -> f64 {
    let g = axis_gap(a, b);
    if g < 0.0 { g } else { separation(a, b) }
}

/// The box poses and the pusher centre's path at `samples` instants of a push (from 0 to its
/// duration), as `model` predicts them.
fn push_trace<M: MotionModel + ?Sized>(
    model: &M,
    push: &Push,
    pusher_radius_m: f64,
    samples: usize,
    stats: &mut PlanStats,
) -> Result<(Vec<PlanarPose>, Vec<[f64; 2]>), PlannerError> {
    if samples < 2 {
        return Err(PlannerError::BadParameter {
            name: "samples",
            value: samples as f64,
            expected: ">= 2",
        });
    }
    push.check()?;
    let mut poses = Vec::with_capacity(samples);
    let mut path = Vec::with_capacity(samples);
    match push.motion {
        PusherMotion::BodyNormal { .. } => {
            let c = push.edge.contact_point(push.size, push.offset_m);
            let n = push.edge.inward_normal();
            // Pusher centre: one radius outside the face, behind the push point (body axes).
            let q = [c[0] - pusher_radius_m * n[0], c[1] - pusher_radius_m * n[1]];
            for k in 0..samples {
                let pose = if k == 0 {
                    push.start
                } else {
                    let t = push.duration_s * k as f64 / (samples - 1) as f64;
                    stats.propagations += 1;
                    model
                        .predict(&Push {
                            duration_s: t,
                            ..*push
                        })?
                        .outcome
                        .pose
                };
                path.push(pose.transform_point(q));
                poses.push(pose);
            }
        }
        PusherMotion::WorldStraight { velocity_m_s, .. } => {
            let c0 = push
                .start
                .transform_point(push.edge.contact_point(push.size, push.offset_m));
            let n0 = crate::push::rotate(push.start.theta_rad, push.edge.inward_normal());
            let q0 = [
                c0[0] - pusher_radius_m * n0[0],
                c0[1] - pusher_radius_m * n0[1],
            ];
            for k in 0..samples {
                let t = push.duration_s * k as f64 / (samples - 1) as f64;
                let pose = if k == 0 {
                    push.start
                } else {
                    stats.propagations += 1;
                    model
                        .predict(&Push {
                            duration_s: t,
                            ..*push
                        })?
                        .outcome
                        .pose
                };
                path.push([q0[0] + velocity_m_s[0] * t, q0[1] + velocity_m_s[1] * t]);
                poses.push(pose);
            }
        }
    }
    Ok((poses, path))
}

/// The pusher centre's world path of a push as `model` predicts it: for
/// [`PusherMotion::BodyNormal`], the push point of the face offset by the pusher radius along
/// the face's outward normal, carried by the box's predicted pose at `samples` instants from 0
/// to the push's duration (a [`PusherMotion::WorldStraight`] push gives its straight line).
///
/// # Errors
/// `samples < 2` ([`PlannerError::BadParameter`]), [`Push::check`]'s errors, the model's.
pub fn pusher_path<M: MotionModel + ?Sized>(
    model: &M,
    push: &Push,
    pusher_radius_m: f64,
    samples: usize,
) -> Result<Vec<[f64; 2]>, PlannerError> {
    let mut stats = PlanStats::default();
    push_trace(model, push, pusher_radius_m, samples, &mut stats).map(|(_, p)| p)
}

/// Samples of a push of `duration_s` for the checks: at most `path_step_m` of travel apart.
fn samples_for(cfg: &RrtConfig, duration_s: f64) -> usize {
    let travel = cfg.push_speed_m_s * duration_s;
    ((travel / cfg.path_step_m).ceil() as usize).clamp(1, 64) + 1
}

/// A candidate primitive of [`steer_in`].
struct Candidate {
    d2: f64,
    push: Push,
}

#[allow(clippy::too_many_arguments)]
fn steer_in<M: MotionModel>(
    ctx: &Ctx<'_>,
    models: &[M],
    reach: &(impl Reach + ?Sized),
    config: &[PlanarPose],
    box_id: usize,
    target: &PlanarPose,
    partner_target: Option<&PlanarPose>,
    stats: &mut PlanStats,
) -> Option<PlanStep> {
    if let Some((h, m)) = ctx.member.get(box_id).copied().flatten() {
        return steer_pair(ctx, reach, config, h, m, target, partner_target, stats);
    }
    let cfg = ctx.cfg;
    let problem = ctx.problem;
    let size = problem.sizes[box_id];
    let start = config[box_id];
    let model = &models[box_id];
    let d0 = ctx.d2(box_id, &start, target);
    let (durations, nd) = cfg.durations_s();
    let mut cands: Vec<Candidate> = Vec::with_capacity(8 * cfg.offsets_per_edge.max(1) as usize);
    for edge in Edge::ALL {
        if shallow_face(edge, size, cfg.min_push_depth_m) {
            continue;
        }
        let (_, half_edge) = edge.half_extents(size);
        for k in 0..cfg.offsets_per_edge.max(1) {
            let offset_m = cfg.offset_m(k, half_edge);
            for &duration_s in &durations[..nd] {
                let push = Push {
                    start,
                    size,
                    edge,
                    offset_m,
                    motion: PusherMotion::BodyNormal {
                        speed_m_s: cfg.push_speed_m_s,
                    },
                    duration_s,
                    pusher_radius_m: problem.pusher_radius_m,
                };
                stats.propagations += 1;
                match model.predict(&push) {
                    Ok(p) => {
                        ctx.predicted.set(true);
                        let d2 = ctx.d2(box_id, &p.outcome.pose, target);
                        if d2 < d0 * (1.0 - 1e-9) {
                            cands.push(Candidate { d2, push });
                        }
                    }
                    Err(e) => {
                        if ctx.first_error.get().is_none() {
                            ctx.first_error.set(Some((box_id, e)));
                        }
                    }
                }
            }
        }
    }
    // Stable: ties keep the enumeration order, so the choice is deterministic.
    cands.sort_by(|a, b| a.d2.total_cmp(&b.d2));
    for c in cands {
        let samples = samples_for(cfg, c.push.duration_s);
        let Ok((poses, path)) = push_trace(model, &c.push, problem.pusher_radius_m, samples, stats)
        else {
            continue;
        };
        if !ctx.valid_push(config, box_id, &poses, &path) || !reach.reachable(&path) {
            continue;
        }
        let mut next = config.to_vec();
        if let Some(last) = poses.last() {
            next[box_id] = *last;
        }
        return Some(PlanStep {
            box_id,
            push: c.push,
            pusher_path_m: path,
            config: next,
        });
    }
    None
}

/// [`steer_in`] for member `m` of hinge `h`: every primitive on that box is a [`PairPush`]
/// predicted by the pair's [`crate::HingedPair::simulate`] (both members move); a candidate
/// must bring the sum of both members' squared distances (the pushed one to `target`, the
/// partner to `partner_target`, or to where it is) down, and never let the members overlap.
#[allow(clippy::too_many_arguments)]
fn steer_pair(
    ctx: &Ctx<'_>,
    reach: &(impl Reach + ?Sized),
    config: &[PlanarPose],
    h: usize,
    m: usize,
    target: &PlanarPose,
    partner_target: Option<&PlanarPose>,
    stats: &mut PlanStats,
) -> Option<PlanStep> {
    let cfg = ctx.cfg;
    let problem = ctx.problem;
    let hinge = &ctx.hinges[h];
    let pair = &hinge.pair;
    let ids = hinge.boxes;
    let (box_id, other) = (ids[m], ids[1 - m]);
    let partner_goal = partner_target.copied().unwrap_or(config[other]);
    let (start, _) = pair_start(hinge, config, m);
    let d = |poses: &[PlanarPose; 2]| {
        ctx.d2(box_id, &poses[m], target) + ctx.d2(other, &poses[1 - m], &partner_goal)
    };
    let d0 = d(&[config[ids[0]], config[ids[1]]]);
    let size = pair.sizes[m];
    let (durations, nd) = cfg.durations_s();
    // The durations ascending, for one integration per edge and offset that stops at each.
    let mut ascending = [0.0; 4];
    for (a, d) in ascending.iter_mut().zip(durations[..nd].iter().rev()) {
        *a = *d;
    }
    let ascending = &ascending[..nd];
    let mut cands: Vec<(f64, PairPush)> =
        Vec::with_capacity(8 * cfg.offsets_per_edge.max(1) as usize);
    for edge in Edge::ALL {
        let (_, half_edge) = edge.half_extents(size);
        for k in 0..cfg.offsets_per_edge.max(1) {
            let offset_m = cfg.offset_m(k, half_edge);
            let push = PairPush {
                start,
                pushed: m,
                edge,
                offset_m,
                motion: PusherMotion::BodyNormal {
                    speed_m_s: cfg.push_speed_m_s,
                },
                duration_s: durations[0],
                pusher_radius_m: problem.pusher_radius_m,
            };
            stats.propagations += 1;
            // Longest first, as the durations are tried.
            let mut found: [Option<f64>; 4] = [None; 4];
            let r = pair.simulate_times(&push, ascending, &mut |j, out| {
                let d2 = d(&out.poses);
                if !out.overlapped && d2 < d0 * (1.0 - 1e-9) {
                    found[nd - 1 - j] = Some(d2);
                }
            });
            if let Err(e) = r {
                if ctx.first_error.get().is_none() {
                    ctx.first_error.set(Some((box_id, e)));
                }
            } else {
                ctx.predicted.set(true);
            }
            for (j, d2) in found[..nd].iter().enumerate() {
                if let Some(d2) = *d2 {
                    cands.push((
                        d2,
                        PairPush {
                            duration_s: durations[j],
                            ..push
                        },
                    ));
                }
            }
        }
    }
    cands.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut times: Vec<f64> = Vec::with_capacity(64);
    'cands: for (_, push) in cands {
        let samples = samples_for(cfg, push.duration_s);
        let single = push.single(pair);
        let c = single.edge.contact_point(size, single.offset_m);
        let nrm = single.edge.inward_normal();
        let r = problem.pusher_radius_m;
        let q = [c[0] - r * nrm[0], c[1] - r * nrm[1]];
        let mut traj = Vec::with_capacity(samples);
        traj.push(start);
        // The samples between the ends in one integration; the end exactly as
        // `HingedPair::simulate` predicts it (the plan's poses are the model's).
        times.clear();
        times.extend((1..samples - 1).map(|k| push.duration_s * k as f64 / (samples - 1) as f64));
        if !times.is_empty() {
            stats.propagations += 1;
            if pair
                .simulate_times(&push, &times, &mut |_, o| traj.push(o.poses))
                .is_err()
            {
                continue 'cands;
            }
        }
        // `samples_for` gives at least 2: the end is always a sample.
        stats.propagations += 1;
        match pair.simulate(&push) {
            Ok(o) => traj.push(o.poses),
            Err(_) => continue 'cands,
        }
        let path: Vec<[f64; 2]> = traj.iter().map(|p| p[m].transform_point(q)).collect();
        if !ctx.valid_pair_push(config, h, m, &traj, &path) || !reach.reachable(&path) {
            continue;
        }
        let mut next = config.to_vec();
        if let Some(last) = traj.last() {
            next[ids[0]] = last[0];
            next[ids[1]] = last[1];
        }
        return Some(PlanStep {
            box_id,
            push: single,
            pusher_path_m: path,
            config: next,
        });
    }
    None
}

/// The best single push of box `box_id` from configuration `config` toward `target` (the
/// greedy step and the steering function): every primitive (4 edges x
/// [`RrtConfig::offsets_per_edge`] x the durations of [`RrtConfig::durations_s`]) is predicted
/// with `models[box_id]`, and the ones that end closer to `target` (in the planner's metric)
/// are collision- and reach-checked from the closest on; the first valid one wins. `None` if
/// no candidate is valid or none gets closer, or for a `box_id` or slices that do not fit the
/// problem.
#[allow(clippy::too_many_arguments)]
pub fn steer<M: MotionModel>(
    problem: &Problem,
    models: &[M],
    reach: &(impl Reach + ?Sized),
    config: &[PlanarPose],
    box_id: usize,
    target: &PlanarPose,
    cfg: &RrtConfig,
    stats: &mut PlanStats,
) -> Option<PlanStep> {
    let n = problem.sizes.len();
    if box_id >= n
        || config.len() != n
        || models.len() != n
        || problem.goal.len() != n
        || !target.is_finite()
        || config.iter().any(|p| !p.is_finite())
        || cfg.check().is_err()
    {
        return None;
    }
    let ctx = Ctx::new(problem, cfg, &[]);
    steer_in(&ctx, models, reach, config, box_id, target, None, stats)
}

/// [`steer`] with known hinges: a push of a hinged box moves its partner too (predicted with
/// the hinge's [`crate::HingedPair`]), and the pair is steered toward `targets` (one pose per
/// box; the pushed box's and its partner's are used). `None` as for [`steer`], and for hinges
/// [`plan_hinged`] refuses.
#[allow(clippy::too_many_arguments)]
pub fn steer_hinged<M: MotionModel>(
    problem: &Problem,
    hinges: &[Hinge],
    models: &[M],
    reach: &(impl Reach + ?Sized),
    config: &[PlanarPose],
    box_id: usize,
    targets: &[PlanarPose],
    cfg: &RrtConfig,
    stats: &mut PlanStats,
) -> Option<PlanStep> {
    let n = problem.sizes.len();
    if targets.len() != n || box_id >= n || check_hinges(problem, hinges).is_err() {
        return None;
    }
    if hinges.is_empty() {
        return steer(
            problem,
            models,
            reach,
            config,
            box_id,
            &targets[box_id],
            cfg,
            stats,
        );
    }
    if config.len() != n
        || models.len() != n
        || problem.goal.len() != n
        || targets.iter().any(|p| !p.is_finite())
        || config.iter().any(|p| !p.is_finite())
        || cfg.check().is_err()
    {
        return None;
    }
    let ctx = Ctx::new(problem, cfg, hinges);
    let partner = ctx.partner(box_id).map(|o| &targets[o]);
    steer_in(
        &ctx,
        models,
        reach,
        config,
        box_id,
        &targets[box_id],
        partner,
        stats,
    )
}

/// Checks the hinges against the problem: distinct box ids in range, each box in at most one
/// hinge (chains are not planned yet), the pair's footprints those of its boxes.
fn check_hinges(problem: &Problem, hinges: &[Hinge]) -> Result<(), PlanError> {
    let n = problem.sizes.len();
    let bad = |what: String| Err(PlanError::BadProblem { what });
    let mut used = vec![false; n];
    for (h, hinge) in hinges.iter().enumerate() {
        let [a, b] = hinge.boxes;
        if a >= n || b >= n || a == b {
            return bad(format!(
                "hinge {h} joins boxes {a} and {b} (two distinct boxes of {n})"
            ));
        }
        for i in [a, b] {
            if used[i] {
                return bad(format!(
                    "box {i} is in more than one hinge (chains are not planned)"
                ));
            }
            used[i] = true;
        }
        if hinge.pair.sizes != [problem.sizes[a], problem.sizes[b]] {
            return bad(format!(
                "hinge {h}: its footprints are not boxes {a} and {b}'s"
            ));
        }
        if hinge
            .pair
            .anchor_in_boxes
            .iter()
            .flatten()
            .any(|v| !v.is_finite())
        {
            return bad(format!("hinge {h}: the anchor is not finite"));
        }
    }
    Ok(())
}

fn check_problem<M>(problem: &Problem, models: &[M]) -> Result<(), PlanError> {
    let n = problem.sizes.len();
    if problem.start.len() != n || problem.goal.len() != n || models.len() != n {
        return Err(PlanError::Lengths {
            sizes: n,
            start: problem.start.len(),
            goal: problem.goal.len(),
            models: models.len(),
        });
    }
    let bad = |what: String| Err(PlanError::BadProblem { what });
    for (i, s) in problem.sizes.iter().enumerate() {
        if let Err(e) = s.check() {
            return bad(format!("box {i}: {e}"));
        }
    }
    for (i, (s, g)) in problem.start.iter().zip(&problem.goal).enumerate() {
        if !s.is_finite() || !g.is_finite() {
            return bad(format!("box {i}: start or goal pose is not finite"));
        }
    }
    let t = &problem.table;
    if !(t.center_m.iter().all(|v| v.is_finite())
        && t.size_m.iter().all(|v| v.is_finite() && *v > 0.0))
    {
        return bad("the table must have a finite centre and a positive size".to_owned());
    }
    let tol = &problem.tolerance;
    if !(tol.position_m.is_finite()
        && tol.position_m > 0.0
        && tol.angle_rad.is_finite()
        && tol.angle_rad > 0.0)
    {
        return bad("the tolerance must be positive".to_owned());
    }
    if !(problem.pusher_radius_m.is_finite() && problem.pusher_radius_m >= 0.0) {
        return bad("the pusher radius must be finite and >= 0".to_owned());
    }
    Ok(())
}

/// The first reason `config` is not a valid configuration: a box off the table, or two boxes
/// overlapping by more than `overlap_allowance_m` (along their best separating axis).
fn config_violation(
    problem: &Problem,
    member: &[Option<(usize, usize)>],
    config: &[PlanarPose],
    center_only: bool,
    overlap_allowance_m: &dyn Fn(BoxSize, BoxSize) -> f64,
) -> Option<String> {
    let n = problem.sizes.len();
    let [x0, x1, y0, y1] = problem.table.bounds();
    for (i, p) in config.iter().enumerate() {
        let fp = Footprint::new(*p, problem.sizes[i]);
        let off = if center_only {
            // A box pushed over the area's edge (the table goes on beyond it) is planned back.
            let m = start_off_table_allowance_m(problem.sizes[i]);
            !(x0 - m..=x1 + m).contains(&p.x_m) || !(y0 - m..=y1 + m).contains(&p.y_m)
        } else {
            table_excess(&fp, &problem.table) > 1e-9
        };
        if off {
            return Some(format!(
                "box {i} at ({:.4}, {:.4}) is off the table",
                p.x_m, p.y_m
            ));
        }
    }
    for i in 0..n {
        for j in i + 1..n {
            let same_hinge = matches!(
                (member.get(i).copied().flatten(), member.get(j).copied().flatten()),
                (Some((h, _)), Some((k, _))) if h == k
            );
            if same_hinge {
                continue;
            }
            let a = Footprint::new(config[i], problem.sizes[i]);
            let b = Footprint::new(config[j], problem.sizes[j]);
            let allowed = overlap_allowance_m(problem.sizes[i], problem.sizes[j]);
            let depth = -axis_gap(&a, &b);
            if depth > allowed {
                return Some(format!(
                    "boxes {i} and {j} overlap by {:.1} mm (at most {:.1} mm allowed)",
                    1e3 * depth,
                    1e3 * allowed
                ));
            }
        }
    }
    None
}

/// How far outside the table's area (the part objects may use; the table goes on beyond it)
/// a box's centre may be in a start configuration, m: half the box's shorter side. A push
/// that ended beyond the planned pose can leave a box there; the search may move it but never
/// farther out.
#[must_use]
pub fn start_off_table_allowance_m(size: BoxSize) -> f64 {
    0.5 * size.length_m.min(size.width_m)
}

/// How deep two boxes' footprints may overlap in a start configuration, m: a quarter of the
/// shorter side of the smaller box, and at least 2 mm. Boxes that touch on the table (a push
/// left them in contact, a cluttered table) are seen overlapping by the camera's footprint
/// noise, and more for tall boxes seen obliquely; the search then moves such a pair apart or
/// leaves it as it is, never closer ([`Ctx::valid_push`]). Deeper overlaps are not touching
/// boxes but a wrong observation, and the start is refused.
#[must_use]
pub fn start_overlap_allowance_m(a: BoxSize, b: BoxSize) -> f64 {
    let shortest = a.length_m.min(a.width_m).min(b.length_m).min(b.width_m);
    (0.25 * shortest).max(0.002)
}

/// How a node was reached: the box, the push, the pusher path.
type NodeStep = (usize, Push, Vec<[f64; 2]>);

struct Tree {
    n: usize,
    configs: Vec<PlanarPose>,
    parent: Vec<usize>,
    steps: Vec<Option<NodeStep>>,
    goal_d2: Vec<f64>,
    exhausted: Vec<bool>,
}

impl Tree {
    fn config(&self, k: usize) -> &[PlanarPose] {
        &self.configs[k * self.n..(k + 1) * self.n]
    }

    fn len(&self) -> usize {
        self.parent.len()
    }

    /// The node nearest the goal among those not yet exhausted.
    fn closest_open(&self) -> Option<usize> {
        (0..self.len())
            .filter(|&k| !self.exhausted[k])
            .min_by(|&a, &b| self.goal_d2[a].total_cmp(&self.goal_d2[b]))
    }

    /// Adds the node `step` reaches from `parent`.
    fn add(&mut self, parent: usize, step: PlanStep, ctx: &Ctx<'_>, goal: &[PlanarPose]) {
        self.goal_d2.push(ctx.config_d2(&step.config, goal));
        self.configs.extend_from_slice(&step.config);
        self.parent.push(parent);
        self.exhausted.push(false);
        self.steps
            .push(Some((step.box_id, step.push, step.pusher_path_m)));
    }

    fn plan(&self, leaf: usize, stats: PlanStats) -> Plan {
        let mut chain = Vec::new();
        let mut k = leaf;
        while k != 0 {
            chain.push(k);
            k = self.parent[k];
        }
        chain.reverse();
        let steps = chain
            .into_iter()
            .filter_map(|k| {
                self.steps[k].as_ref().map(|(box_id, push, path)| PlanStep {
                    box_id: *box_id,
                    push: *push,
                    pusher_path_m: path.clone(),
                    config: self.config(k).to_vec(),
                })
            })
            .collect();
        Plan {
            start: self.config(0).to_vec(),
            steps,
            stats,
        }
    }
}

/// Plans pushes from `problem.start` to a configuration within [`RrtConfig::goal_fraction`] of
/// `problem.tolerance`, with `models[i]` predicting box `i` and `reach` deciding which pusher
/// paths the arm can follow. Deterministic for a seed.
///
/// The start may have boxes partly off the table (their centres at most
/// [`start_off_table_allowance_m`] outside it) or touching, their
/// footprints overlapping by up to [`start_overlap_allowance_m`]: such boxes may move but
/// never worse. The goal must be a valid configuration.
///
/// # Errors
/// [`PlanError`]: inconsistent or out-of-range inputs, an invalid start or goal, a model that
/// fails on every push of a box it had to move, or no plan within
/// [`RrtConfig::max_iterations`].
pub fn plan<M: MotionModel>(
    problem: &Problem,
    models: &[M],
    reach: &(impl Reach + ?Sized),
    cfg: &RrtConfig,
) -> Result<Plan, PlanError> {
    plan_hinged(problem, &[], models, reach, cfg)
}

/// How far apart the anchor's two images may be in the start configuration (camera noise; the
/// first push of the pair rebuilds the partner from the pushed box and the bend), m.
pub const START_ANCHOR_TOLERANCE_M: f64 = 0.01;

/// [`plan`] with known hinges: each hinged pair is one articulated object. A push of either
/// member is predicted with the hinge's [`crate::HingedPair`] (both boxes move; `models` is
/// used for unhinged boxes only), the two members are not kept apart by the clearance (the
/// pair's bend limits do that; a prediction in which they overlap is refused), the pusher
/// stays clear of the partner, and the other boxes keep their clearance from both members. A
/// random sample gives a pair a bend drawn uniformly within its limits. A plan's step then
/// moves the pushed box and its partner. With no hinges this is [`plan`], bit for bit.
///
/// # Errors
/// As [`plan`]; [`PlanError::BadProblem`] for hinges that do not fit the problem (a box id out
/// of range, a box in two hinges, footprints that are not the boxes'),
/// [`PlanError::StartInvalid`] / [`PlanError::GoalInvalid`] for a configuration whose anchor
/// images are farther apart than [`START_ANCHOR_TOLERANCE_M`] / [`ANCHOR_TOLERANCE_M`].
pub fn plan_hinged<M: MotionModel>(
    problem: &Problem,
    hinges: &[Hinge],
    models: &[M],
    reach: &(impl Reach + ?Sized),
    cfg: &RrtConfig,
) -> Result<Plan, PlanError> {
    plan_hinged_until(problem, hinges, models, reach, cfg, &|| false)
}

/// How many iterations [`plan_hinged_until`] runs between two calls of its stop predicate.
pub const STOP_POLL_ITERATIONS: u64 = 16;

/// [`plan_hinged`] that gives up when `stop` returns true: it is asked before the first
/// iteration and then every [`STOP_POLL_ITERATIONS`] iterations (a hinged plan can take
/// minutes; a mission's shutdown flag must end it within a fraction of a second). `stop` does
/// not change the search: a plan that completes is the same as [`plan_hinged`]'s, bit for bit.
///
/// # Errors
/// As [`plan_hinged`]; [`PlanError::Stopped`] when `stop` returned true.
pub fn plan_hinged_until<M: MotionModel>(
    problem: &Problem,
    hinges: &[Hinge],
    models: &[M],
    reach: &(impl Reach + ?Sized),
    cfg: &RrtConfig,
    stop: &dyn Fn() -> bool,
) -> Result<Plan, PlanError> {
    check_problem(problem, models)?;
    cfg.check()?;
    check_hinges(problem, hinges)?;
    check_endpoints(problem, hinges)?;
    let ctx = Ctx::new(problem, cfg, hinges);
    let n = ctx.n();
    let mut stats = PlanStats {
        nodes: 1,
        ..PlanStats::default()
    };
    if (0..n).all(|i| ctx.at_goal(i, &problem.start[i])) {
        return Ok(Plan {
            start: problem.start.clone(),
            steps: Vec::new(),
            stats,
        });
    }
    let mut tree = Tree {
        n,
        configs: problem.start.clone(),
        parent: vec![0],
        steps: vec![None],
        goal_d2: vec![ctx.config_d2(&problem.start, &problem.goal)],
        exhausted: vec![false],
    };
    let mut rng = SplitMix64::new(cfg.seed);
    let mut sampler = Sampler {
        bounds: problem.table.bounds(),
        config: vec![PlanarPose::new(0.0, 0.0, 0.0); n],
    };
    let mut order: Vec<usize> = Vec::with_capacity(n);
    while stats.iterations < cfg.max_iterations {
        if stats.iterations.is_multiple_of(STOP_POLL_ITERATIONS) && stop() {
            return Err(PlanError::Stopped {
                iterations: stats.iterations,
            });
        }
        stats.iterations += 1;
        let greedy = rng.next_f64() < cfg.goal_bias;
        let greedy_node = if greedy { tree.closest_open() } else { None };
        let added = if let Some(node) = greedy_node {
            extend_to_goal(&ctx, models, reach, &mut tree, node, &mut order, &mut stats)
        } else {
            let b = sampler.draw(&ctx, &mut rng);
            extend_to_sample(&ctx, models, reach, &tree, b, &sampler.config, &mut stats)
        };
        if let Some((parent, step)) = added {
            let k = tree.len();
            let done = (0..n).all(|i| ctx.at_goal(i, &step.config[i]));
            tree.add(parent, step, &ctx, &problem.goal);
            stats.nodes = tree.len() as u64;
            if done {
                return Ok(tree.plan(k, stats));
            }
        }
    }
    Err(search_failed(&ctx, &tree, &stats))
}

/// The start and the goal as configurations: each valid (the start's boxes may overlap by
/// [`start_overlap_allowance_m`]), then each hinge's anchor images together.
fn check_endpoints(problem: &Problem, hinges: &[Hinge]) -> Result<(), PlanError> {
    let member = members(problem.sizes.len(), hinges);
    if let Some(reason) = config_violation(
        problem,
        &member,
        &problem.start,
        true,
        &start_overlap_allowance_m,
    ) {
        return Err(PlanError::StartInvalid { reason });
    }
    if let Some(reason) = config_violation(problem, &member, &problem.goal, false, &|_, _| 0.0) {
        return Err(PlanError::GoalInvalid { reason });
    }
    for (h, hinge) in hinges.iter().enumerate() {
        let [a, b] = hinge.boxes;
        let gap = |c: &[PlanarPose]| hinge.pair.anchor_gap_m(&[c[a], c[b]]);
        if gap(&problem.start) > START_ANCHOR_TOLERANCE_M {
            return Err(PlanError::StartInvalid {
                reason: format!(
                    "hinge {h}: the anchor's images in boxes {a} and {b} are {:.4} m apart",
                    gap(&problem.start)
                ),
            });
        }
        if gap(&problem.goal) > ANCHOR_TOLERANCE_M {
            return Err(PlanError::GoalInvalid {
                reason: format!(
                    "hinge {h}: the anchor's images in boxes {a} and {b} are {:.4} m apart",
                    gap(&problem.goal)
                ),
            });
        }
    }
    Ok(())
}

/// The random configurations the search steers toward, drawn into one buffer.
struct Sampler {
    /// The table's `[x0, x1, y0, y1]`.
    bounds: [f64; 4],
    /// The last configuration drawn.
    config: Vec<PlanarPose>,
}

impl Sampler {
    /// Draws the box to move, then a configuration into `self.config`: each box uniform on the
    /// table with its angle uniform over its symmetry period, then each hinge's bend, which
    /// places the hinge's second box. Returns the box.
    fn draw(&mut self, ctx: &Ctx<'_>, rng: &mut SplitMix64) -> usize {
        let [x0, x1, y0, y1] = self.bounds;
        let b = rng.below(ctx.n());
        for (i, s) in self.config.iter_mut().enumerate() {
            *s = PlanarPose::new(
                x0 + (x1 - x0) * rng.next_f64(),
                y0 + (y1 - y0) * rng.next_f64(),
                ctx.periods[i] * rng.next_f64(),
            );
        }
        // Only with hinges: more draws would change the unhinged stream.
        for hinge in ctx.hinges {
            let bend = match hinge.pair.plan_range_rad() {
                Some([lo, hi]) => lo + (hi - lo) * rng.next_f64(),
                None => std::f64::consts::TAU * rng.next_f64(),
            };
            let [a, b] = hinge.boxes;
            self.config[b] = hinge.pair.other_pose(0, &self.config[a], bend);
        }
        b
    }
}

/// The greedy half of an iteration: from `node`, steers the boxes not at their goal, farthest
/// first, toward the goal; the first push found is the new edge. A node from which no box
/// moves is marked exhausted.
fn extend_to_goal<M: MotionModel>(
    ctx: &Ctx<'_>,
    models: &[M],
    reach: &(impl Reach + ?Sized),
    tree: &mut Tree,
    node: usize,
    order: &mut Vec<usize>,
    stats: &mut PlanStats,
) -> Option<(usize, PlanStep)> {
    let goal = &ctx.problem.goal;
    let config = tree.config(node).to_vec();
    order.clear();
    order.extend((0..ctx.n()).filter(|&i| !ctx.at_goal(i, &config[i])));
    order.sort_by(|&a, &b| {
        ctx.d2(b, &config[b], &goal[b])
            .total_cmp(&ctx.d2(a, &config[a], &goal[a]))
    });
    for &b in order.iter() {
        let partner = ctx.partner(b).map(|o| &goal[o]);
        let step = steer_in(ctx, models, reach, &config, b, &goal[b], partner, stats);
        if let Some(step) = step {
            return Some((node, step));
        }
    }
    tree.exhausted[node] = true;
    None
}

/// The random half of an iteration: from the node nearest `sample`, steers box `b` toward its
/// pose in `sample`.
fn extend_to_sample<M: MotionModel>(
    ctx: &Ctx<'_>,
    models: &[M],
    reach: &(impl Reach + ?Sized),
    tree: &Tree,
    b: usize,
    sample: &[PlanarPose],
    stats: &mut PlanStats,
) -> Option<(usize, PlanStep)> {
    let node = (0..tree.len())
        .min_by(|&a, &c| {
            ctx.config_d2(tree.config(a), sample)
                .total_cmp(&ctx.config_d2(tree.config(c), sample))
        })
        .unwrap_or(0);
    let config = tree.config(node).to_vec();
    let partner = ctx.partner(b).map(|o| &sample[o]);
    steer_in(ctx, models, reach, &config, b, &sample[b], partner, stats).map(|step| (node, step))
}

/// The error of a search that ran out of iterations: the model's, when no prediction ever
/// succeeded, else how close it came.
fn search_failed(ctx: &Ctx<'_>, tree: &Tree, stats: &PlanStats) -> PlanError {
    if !ctx.predicted.get()
        && let Some((box_id, source)) = ctx.first_error.get()
    {
        return PlanError::Model { box_id, source };
    }
    let closest = tree.goal_d2.iter().copied().fold(f64::INFINITY, f64::min);
    PlanError::NoPlan {
        iterations: stats.iterations,
        nodes: stats.nodes,
        propagations: stats.propagations,
        closest_m: closest.sqrt(),
    }
}

/// Checks a plan against its problem, independently of the planner's metric and models: the
/// plan starts at `problem.start`; each step moves exactly one box (the others are bit-for-bit
/// where they were), its push starts from that box's previous pose with the box's footprint,
/// its pusher path starts one pusher radius from the pushed box; every configuration after a
/// step has every box on the table and no two boxes overlapping (pairs that already overlapped
/// at the start may not overlap more, and boxes within 1 mm may press 2 mm further into each
/// other, never deeper than [`start_overlap_allowance_m`]), the pusher path never enters another box; the last
/// configuration is within `problem.tolerance` of the goal.
///
/// # Errors
/// A sentence naming the first violation.
pub fn check_plan(problem: &Problem, plan: &Plan) -> Result<(), String> {
    let n = problem.sizes.len();
    if problem.start.len() != n || problem.goal.len() != n {
        return Err("the problem does not have one start and one goal per box".to_owned());
    }
    if plan.start != problem.start {
        return Err("the plan does not start at the problem's start".to_owned());
    }
    let fp = |c: &[PlanarPose], i: usize| Footprint::new(c[i], problem.sizes[i]);
    let start_sep =
        |i: usize, j: usize| signed_separation(&fp(&plan.start, i), &fp(&plan.start, j));
    let mut prev: &[PlanarPose] = &plan.start;
    for (k, step) in plan.steps.iter().enumerate() {
        let s = k + 1;
        let b = step.box_id;
        if b >= n {
            return Err(format!("step {s} pushes box {b}, but there are {n}"));
        }
        if step.config.len() != n {
            return Err(format!(
                "step {s} has {} poses for {n} boxes",
                step.config.len()
            ));
        }
        for i in (0..n).filter(|&i| i != b) {
            if step.config[i] != prev[i] {
                return Err(format!("step {s} pushes box {b} but moves box {i} too"));
            }
        }
        if step.push.start != prev[b] {
            return Err(format!(
                "step {s}: the push starts from a pose that is not box {b}'s"
            ));
        }
        if step.push.size != problem.sizes[b] {
            return Err(format!(
                "step {s}: the push has the wrong footprint for box {b}"
            ));
        }
        if let Err(e) = step.push.check() {
            return Err(format!("step {s}: bad push: {e}"));
        }
        let Some(first) = step.pusher_path_m.first() else {
            return Err(format!("step {s}: empty pusher path"));
        };
        let d = fp(prev, b).distance_to_point(*first);
        if (d - problem.pusher_radius_m).abs() > 1e-6 {
            return Err(format!(
                "step {s}: the pusher starts {d:.4} m from box {b}, not one radius"
            ));
        }
        for i in 0..n {
            let f = fp(&step.config, i);
            if table_excess(&f, &problem.table) > 1e-9
                && table_excess(&f, &problem.table)
                    > table_excess(&fp(&plan.start, i), &problem.table)
            {
                return Err(format!("step {s}: box {i} is off the table"));
            }
            if i != b && path_overlaps(&step.pusher_path_m, problem.pusher_radius_m, &fp(prev, i)) {
                return Err(format!("step {s}: the pusher runs into box {i}"));
            }
            for j in i + 1..n {
                let now = signed_separation(&f, &fp(&step.config, j));
                let before = signed_separation(&fp(prev, i), &fp(prev, j));
                let floor = start_overlap_allowance_m(problem.sizes[i], problem.sizes[j]);
                let pressed = before < CONTACT_M
                    && now >= (before - CONTACT_SLACK_M).max(-floor).min(before) - 1e-12;
                if now < 0.0 && now < start_sep(i, j) - 1e-12 && !pressed {
                    return Err(format!("step {s}: boxes {i} and {j} overlap"));
                }
            }
        }
        prev = &step.config;
    }
    for (i, p) in prev.iter().enumerate() {
        if !problem
            .tolerance
            .reached(p, &problem.goal[i], problem.sizes[i])
        {
            return Err(format!("box {i} ends outside the goal tolerance"));
        }
    }
    Ok(())
}
