//! The execution loop of paper section IV-C as a state machine over a [`World`]: observe, plan,
//! push the box farthest from its next planned pose (the push computed from its OBSERVED pose),
//! observe, learn, replan when the world drifts from the plan.
//!
//! An [`Executor`] (made by [`Executor::builder`]) is in one [`Phase`] at a time and
//! [`Executor::step`] moves it on by one; [`Executor::run`] steps it to the end. The phases:
//! 1. [`Phase::Observe`]: the first [`World::observe`] (the arm out of the camera's view).
//! 2. [`Phase::Explore`] (with a hinge detector only): exploratory turning pushes of a box with
//!    a close neighbour, so the detector sees a hinge before the first plan.
//! 3. [`Phase::Plan`]: every box within [`Problem::tolerance`] of its goal ends the run with
//!    [`StopReason::Success`]. Without a current plan, plan from the observed configuration
//!    ([`plan_retrying`]) with each box's current learned model frozen ([`ExecModel::freeze`]).
//!    No plan found: one push toward the goal itself ([`ExecConfig::toward_goal_without_plan`])
//!    is the plan, and so on while such a push is predicted to get closer; then plan again, and
//!    a second "no plan" with no such push ends the run.
//! 4. [`Phase::Push`]: the box farthest from its pose in the plan's next configuration that
//!    some push brings closer is pushed toward that pose by [`crate::rrt::steer_hinged`] from
//!    its observed pose; [`World::push`] executes it.
//! 5. [`Phase::Learn`]: observe; that box's model learns from the push ([`learn_step`]; a member
//!    of a hinged pair: the pair's filter, [`PairEkf`], from both members). Observed
//!    configuration within [`ExecConfig::replan_position_m`] and [`ExecConfig::replan_angle_rad`]
//!    of the plan's next configuration: the plan advances; else it is dropped.
//! 6. [`Phase::Replan`]: the plan is dropped (used up, no push makes progress, the arm refused
//!    the push) and the next [`Phase::Plan`] plans again.
//! 7. [`Phase::Stopped`]: the run is over ([`Executor::finish`] gives the report).
//!
//! A push the arm refuses ([`WorldError::Refused`]) is banned (its pusher path counts as
//! unreachable from then on) and the loop replans, up to [`ExecConfig::max_refused`] times. So
//! is a push whose outcome was an outlier (the box did not move like a push: the pusher missed
//! it, slid off a corner, it hit another) twice from the same place: not learned from, the
//! model predicts the same push again, and the world answers it the same way. (Banned at the
//! first outlier, the short pushes near a goal, often outliers of a few millimetres, were
//! taken away one by one.) The
//! loop never panics on what a world returns: a missing box, a non-finite pose or a malformed
//! observation is a [`StopReason`]. What happens is reported as typed [`ExecEvent`]s in a
//! [`Progress`]; their `Display` is the progress text.

use std::collections::VecDeque;
use std::fmt;
use std::marker::PhantomData;

use serde::{Deserialize, Serialize};
use slp_hal::PlanarPose;

use crate::error::PlannerError;
use crate::geometry::{Footprint, separation};
use crate::hinged::{BendRange, HingedPair, PairEkf, PairObservation, PairPush};
use crate::learner::{Estimate, Noise, Observation};
use crate::model::{
    EstimatorKind, LearnedViscous, MotionModel, PushRecord, StepReport, learn_step,
};
use crate::problem::{Hinge, Plan, PlanStep, Problem, Reach, pose_error};
use crate::push::{BoxSize, Push};
use crate::rrt::{
    PlanError, PlanningModel, RrtConfig, START_ANCHOR_TOLERANCE_M, pair_start, plan_hinged_until,
    steer_hinged,
};
use crate::viscous::Viscous;

/// What the executor drives: the camera and the arm. The application implements it over its
/// nodes and the simulator; tests implement it over a model.
pub trait World {
    /// Moves the arm out of the camera's view and observes: one entry per box id 0..N (`None`:
    /// not seen).
    ///
    /// # Errors
    /// A [`WorldError`]; [`WorldError::Refused`] counts as a fault here.
    fn observe(&mut self) -> Result<Vec<Option<PlanarPose>>, WorldError>;

    /// Executes one push: approach above `step.pusher_path_m[0]` at a safe height, descend,
    /// follow the path at push height over `step.push.duration_s`, retreat upwards.
    ///
    /// # Errors
    /// A [`WorldError`]; [`WorldError::Refused`] when the arm cannot execute this push (the
    /// executor then tries another).
    fn push(&mut self, step: &PlanStep) -> Result<PushFeedback, WorldError>;

    /// Whether someone asked the run to stop (a shutdown signal). Polled while the planner
    /// searches, so a long plan does not outlive the request; the run then ends with
    /// [`StopReason::Stopped`]. The default never stops.
    fn stop_requested(&self) -> bool {
        false
    }
}

/// What the arm measured during a push.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PushFeedback {
    /// Mean pusher force magnitude over the push, N (from joint efforts, `J^T F = tau`); `None`
    /// without an estimate.
    pub mean_force_n: Option<f64>,
}

/// Why a world call failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum WorldError {
    /// The hardware (or simulator) failed: the run ends.
    #[error("hardware fault: {0}")]
    Fault(String),
    /// The arm cannot execute this push (out of reach, IK failure): another push is tried.
    #[error("the arm cannot execute the push: {0}")]
    Refused(String),
    /// Someone stopped the run.
    #[error("stopped: {0}")]
    Stopped(String),
}

/// Settings of the execution loop.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ExecConfig {
    /// Pushes allowed.
    pub max_pushes: u32,
    /// Replan when a box is farther than this from its pose in the plan's next configuration,
    /// m.
    pub replan_position_m: f64,
    /// Replan when a box's orientation is farther than this from the plan's (modulo its
    /// symmetry), rad.
    pub replan_angle_rad: f64,
    /// The planner's settings (each replan uses `seed + replans`).
    pub rrt: RrtConfig,
    /// The estimator each box's model learns with.
    pub estimator: EstimatorKind,
    /// Mass guessed for every box, kg (sets the initial `alpha1`).
    pub mass_guess_kg: f64,
    /// Refused pushes tolerated before giving up.
    pub max_refused: u32,
    /// When the planner finds no plan, push toward the goal itself while some push is
    /// predicted to get closer ([`steer_hinged`] toward the goal), and plan again when none
    /// is; `false`: a "no plan" ends the run.
    #[serde(default = "yes")]
    pub toward_goal_without_plan: bool,
    /// The loop's thresholds and counts.
    #[serde(default)]
    pub tuning: ExecTuning,
}

/// `true`, the default of a stored [`ExecConfig`] without the field.
fn yes() -> bool {
    true
}

impl Default for ExecConfig {
    fn default() -> Self {
        Self {
            max_pushes: 60,
            replan_position_m: 0.01,
            replan_angle_rad: 0.1,
            rrt: RrtConfig::default(),
            estimator: EstimatorKind::Rls,
            mass_guess_kg: 0.4,
            max_refused: 5,
            toward_goal_without_plan: true,
            tuning: ExecTuning::default(),
        }
    }
}

/// The thresholds and counts the execution loop decides with; the defaults are the measured
/// ones (the evidence is in `docs/planner-notes.md`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ExecTuning {
    /// A push whose observed end is farther from its prediction than this fraction of the
    /// pusher's travel (at least [`Self::outlier_min_travel_m`]) is an outlier and is not
    /// learned from: the pusher slid off a corner, the box hit another. Default 0.6.
    pub outlier_travel_fraction: f64,
    /// The pusher travel [`Self::outlier_travel_fraction`] is at least taken of, m. Default
    /// 0.01.
    pub outlier_min_travel_m: f64,
    /// ... or whose heading is this far off its prediction, rad. Default 0.5.
    pub outlier_angle_rad: f64,
    /// Prior standard deviation of the log friction load of each box of a hinged pair's filter
    /// ([`PairEkf::with_c_prior`], started from the boxes' own models when the pair is first
    /// pushed): the loads are guesses from one mass for all, and their ratio, which decides how
    /// the pair bends, is not known at all. Default 1.0.
    pub pair_load_log_std: f64,
    /// ... and of each box's log `c` (a footprint's guess, or what the box learned alone).
    /// Default 0.25.
    pub pair_c_log_std: f64,
    /// How much farther than [`ExecConfig::replan_position_m`] and
    /// [`ExecConfig::replan_angle_rad`] a member of a hinged pair may be from the plan before
    /// the executor replans (a factor). The pair model predicts the partner a push drags to
    /// about 5 mm and 5-12 degrees, so at the single-box thresholds nearly every pair push
    /// would replan, and a run that follows only the first step of each new random tree
    /// wanders. The plan's configurations stay waypoints: every push is computed (and checked
    /// for collisions and reach) from the observed poses. Default 2.5.
    pub hinged_replan_factor: f64,
    /// Looks before a missing box (or an observation the world could not make,
    /// [`WorldError::Refused`]) ends the run: a dropped frame or a hand passing over the table
    /// is transient, a box that fell off the table is not. Default 3.
    pub observe_attempts: u32,
    /// A box whose sides differ by less than this fraction of the longer one may be seen with
    /// its axes swapped: a camera measures its sides to a few millimetres, so "length" and
    /// "breadth" can trade places between two frames, and its heading jumps by a quarter turn.
    /// Default 0.15.
    pub ambiguous_sides_fraction: f64,
    /// Margin the bend limits of a detected hinge keep between the two boxes, m. Default 0.002.
    pub detected_bend_margin_m: f64,
    /// How far beyond the bends the camera has told a detected pair's boxes apart at (and the
    /// goal's bend) its planned bends may go, rad. Default 0.
    pub seen_bend_slack_rad: f64,
    /// A box with another box closer than this (footprint to footprint) at the first
    /// observation gets exploratory pushes before the first plan when the executor detects
    /// hinges, m. Default 0.03.
    pub explore_neighbour_m: f64,
    /// The turn an exploratory push steers toward, rad: enough to bend a pair with a heavy
    /// partner so that the detector's anchor gate sees it within the exploratory pushes.
    /// Default 0.25.
    pub explore_turn_rad: f64,
    /// Exploratory pushes before the first plan, at most. Default 4.
    pub explore_pushes: usize,
    /// Replans in a row without a push that end the run with [`StopReason::NoPlan`]. Default 3.
    pub max_idle_replans: u32,
    /// A box closer than this to its pose in the plan's next configuration (planner's metric,
    /// m) needs no push for that step. Default 0.001.
    pub step_reached_m: f64,
    /// How plans are retried ([`plan_retrying`]).
    pub plan: PlanTuning,
}

impl Default for ExecTuning {
    fn default() -> Self {
        Self {
            outlier_travel_fraction: 0.6,
            outlier_min_travel_m: 0.01,
            outlier_angle_rad: 0.5,
            pair_load_log_std: 1.0,
            pair_c_log_std: 0.25,
            hinged_replan_factor: 2.5,
            observe_attempts: 3,
            ambiguous_sides_fraction: 0.15,
            detected_bend_margin_m: 0.002,
            seen_bend_slack_rad: 0.0,
            explore_neighbour_m: 0.03,
            explore_turn_rad: 0.25,
            explore_pushes: 4,
            max_idle_replans: 3,
            step_reached_m: 1e-3,
            plan: PlanTuning::default(),
        }
    }
}

/// How one plan is searched for ([`PlanTuning::plan_retrying`]): restarts with fresh seeds,
/// and a search for a shorter plan when the first is long.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default)]
pub struct PlanTuning {
    /// Seeds tried before a plan without hinges counts as failed, each with the whole
    /// iteration budget. Default 3.
    pub attempts: u64,
    /// With hinges, the iteration budget of one plan in multiples of the configured one, spent
    /// in restarts ([`PlanTuning::budgets`]): a random tree that fails on one seed often plans
    /// on the next. Default 5.
    pub hinged_attempts: u64,
    /// The first restart's iteration budget of a plan with hinges; each next one doubles, up
    /// to the configured budget: a tree that has not found the goal early seldom does later,
    /// so short restarts beat one long search. Default 500.
    pub hinged_first_budget: u64,
    /// A plan longer than the caller's `prefer_steps` is followed by up to this many more
    /// attempts (fresh seeds, each with the budget that found it), and the shortest plan is
    /// kept: a random tree returns the first path it finds, whose length varies by half between
    /// seeds, and each push of it costs a push of the run. Default 3.
    pub shorter_attempts: u64,
    /// Without hinges the executor prefers plans of at most this many pushes per box outside
    /// the tolerance (and at most half the pushes left): a longer one is compared with
    /// [`Self::shorter_attempts`] more. Default 5.
    pub prefer_pushes_per_box: usize,
    /// The shorter-plan attempts after a plan found at restart `k` take the seeds
    /// `shorter_seed_base + shorter_attempts * k + j` of the restarts' seed stream (restart `k`
    /// takes `k`). Default 8.
    pub shorter_seed_base: u64,
}

impl Default for PlanTuning {
    fn default() -> Self {
        Self {
            attempts: 3,
            hinged_attempts: 5,
            hinged_first_budget: 500,
            shorter_attempts: 3,
            shorter_seed_base: 8,
            prefer_pushes_per_box: 5,
        }
    }
}

impl PlanTuning {
    /// The iteration budgets of the attempts of one plan, in order, for a configured budget of
    /// `max_iterations`: [`Self::attempts`] times `max_iterations` without hinges; with hinges
    /// doubling restarts from [`Self::hinged_first_budget`] (capped at `max_iterations`) whose
    /// sum is `hinged_attempts * max_iterations`.
    #[must_use]
    pub fn budgets(&self, hinged: bool, max_iterations: u64) -> Vec<u64> {
        if !hinged {
            return vec![max_iterations; self.attempts as usize];
        }
        let total = self.hinged_attempts.saturating_mul(max_iterations);
        let mut budgets = Vec::new();
        let mut spent = 0u64;
        let mut next = self.hinged_first_budget.min(max_iterations).max(1);
        while spent < total {
            let b = next.min(total - spent);
            budgets.push(b);
            spent += b;
            next = next.saturating_mul(2).min(max_iterations.max(1));
        }
        budgets
    }

    /// [`crate::rrt::plan_hinged_until`] with one seed per budget of [`Self::budgets`] (a
    /// random tree that failed within its budget often succeeds with another seed); the last
    /// error when none does. Hinged pairs plan toward their goals moved onto the hinges' models
    /// ([`planning_goal`]), and a plan of more than `prefer_steps` pushes is compared with
    /// [`Self::shorter_attempts`] more (the shortest is returned; ties keep the first).
    ///
    /// # Errors
    /// The last [`PlanError::NoPlan`] when no attempt plans; any other planner error at once.
    #[allow(clippy::too_many_arguments)]
    pub fn plan_retrying(
        &self,
        problem: &Problem,
        hinges: &[Hinge],
        models: &[PlanningModel],
        reach: &(impl Reach + ?Sized),
        rrt: &RrtConfig,
        prefer_steps: usize,
        stop: &dyn Fn() -> bool,
    ) -> Result<Plan, PlanError> {
        let moved;
        let problem = if hinges.is_empty() {
            problem
        } else {
            moved = Problem {
                goal: planning_goal(problem, hinges),
                ..problem.clone()
            };
            &moved
        };
        let seed = |k: u64| rrt.seed.wrapping_add(k.wrapping_mul(0x9E37_79B9_7F4A_7C15));
        let budgets = self.budgets(!hinges.is_empty(), rrt.max_iterations);
        let mut last = None;
        for (k, &budget) in (0u64..).zip(&budgets) {
            let cfg = RrtConfig {
                seed: seed(k),
                max_iterations: budget,
                ..*rrt
            };
            match plan_hinged_until(problem, hinges, models, reach, &cfg, stop) {
                Ok(p) if p.steps.len() <= prefer_steps => return Ok(p),
                Ok(mut best) => {
                    // Further seeds after the restarts' (none repeats one tried: the restarts
                    // after `k` are not run).
                    let more = self.shorter_seed_base;
                    for j in 0..self.shorter_attempts {
                        let cfg = RrtConfig {
                            seed: seed(more + k * self.shorter_attempts + j),
                            ..cfg
                        };
                        match plan_hinged_until(problem, hinges, models, reach, &cfg, stop) {
                            Ok(p) if p.steps.len() < best.steps.len() => best = p,
                            Ok(_) | Err(PlanError::NoPlan { .. }) => {}
                            Err(e @ PlanError::Stopped { .. }) => return Err(e),
                            Err(_) => break,
                        }
                        if best.steps.len() <= prefer_steps {
                            break;
                        }
                    }
                    return Ok(best);
                }
                Err(e @ PlanError::NoPlan { .. }) => last = Some(e),
                Err(e) => return Err(e),
            }
        }
        Err(last.unwrap_or(PlanError::BadConfig {
            what: "no planning attempt".to_owned(),
        }))
    }
}

/// [`PlanTuning::plan_retrying`] with the default [`PlanTuning`].
///
/// # Errors
/// As [`PlanTuning::plan_retrying`].
pub fn plan_retrying(
    problem: &Problem,
    hinges: &[Hinge],
    models: &[PlanningModel],
    reach: &(impl Reach + ?Sized),
    rrt: &RrtConfig,
    prefer_steps: usize,
    stop: &dyn Fn() -> bool,
) -> Result<Plan, PlanError> {
    PlanTuning::default().plan_retrying(problem, hinges, models, reach, rrt, prefer_steps, stop)
}

/// A motion model the executor plans with and learns, one per box: a [`MotionModel`] that
/// also states its estimate, gives the viscous parameters a hinged pair is modelled with, and
/// freezes into the planner's [`PlanningModel`] for one planning round. The planner plans with
/// the viscous family, so that is what implements it ([`LearnedViscous`], the default).
pub trait ExecModel: MotionModel + Sized {
    /// A model of a box of `size` whose friction is unknown, learning with `estimator`, its
    /// mass guessed `mass_guess_kg`.
    ///
    /// # Errors
    /// A degenerate size or mass, or an estimator this model does not run.
    fn for_box(
        estimator: EstimatorKind,
        size: BoxSize,
        mass_guess_kg: f64,
    ) -> Result<Self, PlannerError>;

    /// The current estimate and its uncertainty.
    fn estimate(&self) -> Estimate;

    /// The viscous parameters a hinged pair with this box as a member is modelled with.
    fn viscous(&self) -> Viscous;

    /// The model frozen for one planning round with `rrt` on a box of `size`.
    ///
    /// # Errors
    /// A model the planner cannot use.
    fn freeze(&self, size: BoxSize, rrt: &RrtConfig) -> Result<PlanningModel, PlannerError>;

    /// One predict-observe-update step of `push`, executed with the pusher centre along
    /// `path_m` (the plan step's commanded path, uniform in time over the push's duration).
    /// The default learns from the primitive ([`learn_step`]).
    ///
    /// # Errors
    /// As [`learn_step`].
    fn learn_executed(
        &mut self,
        push: &Push,
        path_m: &[[f64; 2]],
        observed: &Observation,
    ) -> Result<StepReport, PlannerError> {
        let _ = path_m;
        learn_step(self, push, observed)
    }
}

impl ExecModel for crate::friction_learner::LearnedFriction {
    fn for_box(
        estimator: EstimatorKind,
        size: BoxSize,
        mass_guess_kg: f64,
    ) -> Result<Self, PlannerError> {
        if estimator != EstimatorKind::Friction {
            return Err(PlannerError::Unsupported {
                what: "LearnedFriction runs the friction estimator only",
            });
        }
        Self::for_box(size, mass_guess_kg, crate::learner::Noise::default())
    }

    fn estimate(&self) -> Estimate {
        Self::estimate(self)
    }

    fn viscous(&self) -> Viscous {
        Self::viscous(self)
    }

    /// Per primitive of the planner's table, the viscous model with the `c` the fit is
    /// equivalent to for that push ([`crate::LearnedFriction::planning_c_at`]); the mean one
    /// ([`Self::viscous`]) for any other push.
    fn freeze(&self, size: BoxSize, rrt: &RrtConfig) -> Result<PlanningModel, PlannerError> {
        let fallback = Self::viscous(self);
        let mut table = Vec::with_capacity(4 * rrt.offsets_per_edge.max(1) as usize);
        for edge in crate::push::Edge::ALL {
            let (_, half_edge) = edge.half_extents(size);
            for k in 0..rrt.offsets_per_edge.max(1) {
                let offset_m = rrt.offset_m(k, half_edge);
                let model = self
                    .planning_c_at(size, edge, offset_m)
                    .ok()
                    .and_then(|c| Viscous::new(fallback.alpha1, fallback.alpha1 * c * c).ok())
                    .unwrap_or(fallback);
                table.push((edge, offset_m, model));
            }
        }
        Ok(PlanningModel::from_table(fallback, table))
    }

    /// Predicts and learns along the commanded path (the learned pusher friction applied).
    fn learn_executed(
        &mut self,
        push: &Push,
        path_m: &[[f64; 2]],
        observed: &Observation,
    ) -> Result<StepReport, PlannerError> {
        if path_m.len() < 2 {
            return learn_step(self, push, observed);
        }
        let track = crate::learner::PusherTrack {
            points_m: path_m.to_vec(),
            dt_s: push.duration_s / (path_m.len() - 1) as f64,
            mu_pusher: 0.0,
            radius_m: push.pusher_radius_m.max(1e-4),
        };
        let prediction = self.predict_along(push, &track)?;
        let p = prediction.outcome.pose;
        let report = StepReport {
            prediction,
            prediction_error_m: (p.x_m - observed.pose.x_m).hypot(p.y_m - observed.pose.y_m),
            prediction_error_rad: slp_hal::math::wrap_angle(p.theta_rad - observed.pose.theta_rad)
                .abs(),
        };
        self.update_along(push, &track, observed)?;
        Ok(report)
    }
}

impl ExecModel for LearnedViscous {
    fn for_box(
        estimator: EstimatorKind,
        size: BoxSize,
        mass_guess_kg: f64,
    ) -> Result<Self, PlannerError> {
        LearnedViscous::for_box(estimator, size.length_m, size.width_m, mass_guess_kg)
    }

    fn estimate(&self) -> Estimate {
        LearnedViscous::estimate(self)
    }

    fn viscous(&self) -> Viscous {
        self.model()
    }

    fn freeze(&self, size: BoxSize, rrt: &RrtConfig) -> Result<PlanningModel, PlannerError> {
        PlanningModel::snapshot(self, size, rrt)
    }
}

/// `goal` with the members of each hinge moved onto the hinge's model: the boxes of a pair whose
/// anchor images at the goal are apart by `g` (at most `max_gap_m`) each moved by half of it,
/// bringing the two images together, headings kept. A detected anchor is a few millimetres off the true one, so
/// a goal that the true hinge reaches exactly can leave the two images of the modelled anchor
/// 2-5 mm apart at a bend other than the observed one, and a goal off the model's manifold is
/// one the planner refuses ([`PlanError::GoalInvalid`]). Larger gaps are left as they are (the
/// model, not the goal, is wrong then).
#[must_use]
pub fn goal_on_hinges(goal: &[PlanarPose], hinges: &[Hinge], max_gap_m: f64) -> Vec<PlanarPose> {
    let mut out = goal.to_vec();
    for h in hinges {
        let [a, b] = h.boxes;
        if a >= goal.len() || b >= goal.len() || a == b {
            continue;
        }
        let pa = h.pair.anchor_world(0, &goal[a]);
        let pb = h.pair.anchor_world(1, &goal[b]);
        let g = [pa[0] - pb[0], pa[1] - pb[1]];
        let gap = g[0].hypot(g[1]);
        if !(gap.is_finite() && gap <= max_gap_m) {
            continue;
        }
        out[a].x_m -= 0.5 * g[0];
        out[a].y_m -= 0.5 * g[1];
        out[b].x_m += 0.5 * g[0];
        out[b].y_m += 0.5 * g[1];
    }
    out
}

/// Learns hinge `hinge`'s pair filter (in `filters`, by its boxes; made from `hinge.pair`, whose
/// parameters are the boxes' own models', on the pair's first push) from the push `push` of its
/// member `b` observed from `before` to `after`: both members' final poses and the pusher
/// force when there is one (an update the force makes fail is done again without it). The
/// push is rebuilt as the [`PairPush`] the planner predicted: the pushed member's observed
/// start, the partner rebuilt on the hinge at the observed bend.
fn learn_pair(
    filters: &mut Vec<([usize; 2], PairEkf)>,
    hinge: &Hinge,
    b: usize,
    [before, after]: [&[PlanarPose]; 2],
    push: &crate::push::Push,
    force_n: Option<f64>,
    tuning: &ExecTuning,
) -> Result<(), PlannerError> {
    let ids = hinge.boxes;
    let m = usize::from(ids[1] == b);
    let (start, _) = pair_start(hinge, before, m);
    let pair_push = PairPush {
        start,
        pushed: m,
        edge: push.edge,
        offset_m: push.offset_m,
        motion: push.motion,
        duration_s: push.duration_s,
        pusher_radius_m: push.pusher_radius_m,
    };
    let observed = PairObservation {
        poses: [after[ids[0]], after[ids[1]]],
        mean_force_n: force_n,
    };
    let i = match filters.iter().position(|(k, _)| *k == ids) {
        Some(i) => i,
        None => {
            let f = PairEkf::with_c_prior(
                hinge.pair,
                tuning.pair_load_log_std,
                tuning.pair_c_log_std,
                Noise::default(),
            )?;
            filters.push((ids, f));
            filters.len() - 1
        }
    };
    let filter = &mut filters[i].1;
    // The hinge's current geometry (a re-detected anchor, the bends seen so far); its
    // parameters are the filter's own.
    filter.pair = hinge.pair.with_params(filter.model().params)?;
    let mut trial = *filter;
    match trial.update(&pair_push, &observed) {
        Ok(()) => {}
        Err(e) if force_n.is_none() => return Err(e),
        Err(_) => {
            trial = *filter;
            trial.update(
                &pair_push,
                &PairObservation {
                    mean_force_n: None,
                    ..observed
                },
            )?;
        }
    }
    *filter = trial;
    Ok(())
}

/// One push toward the goal itself, for when the planner found no plan: [`steer_hinged`] from
/// the observed configuration (`problem.start`) toward the goal the planner aims at
/// ([`planning_goal`]), trying the boxes outside the tolerance farthest first (planner's
/// metric); `None` when no push is predicted to bring any of them (with its partner) closer.
/// The planner's "no plan" is about the whole way to the goal region; a push that gets closer
/// is still progress, and the next iteration plans again from where it ends.
fn toward_goal(
    problem: &Problem,
    hinges: &[Hinge],
    models: &[PlanningModel],
    reach: &(impl Reach + ?Sized),
    rrt: &RrtConfig,
) -> Option<PlanStep> {
    let goal = planning_goal(problem, hinges);
    let obs = &problem.start;
    let n = problem.sizes.len();
    if goal.len() != n || obs.len() != n {
        return None;
    }
    let away = farthest_first(
        obs,
        &goal,
        &problem.sizes,
        rrt.angle_weight_m_per_rad,
        |i, _| {
            !problem
                .tolerance
                .reached(&obs[i], &goal[i], problem.sizes[i])
        },
    );
    let mut stats = crate::problem::PlanStats::default();
    away.iter().find_map(|&i| {
        steer_hinged(
            problem, hinges, models, reach, obs, i, &goal, rrt, &mut stats,
        )
    })
}

/// The goal the planner aims at ([`plan_retrying`], and the pushes toward the goal without a
/// plan): `problem.goal` with each hinged pair moved onto its hinge's model
/// ([`goal_on_hinges`], gaps up to half the position tolerance, so a box ends within the
/// tolerance of its own goal when it is within the planner's goal fraction of the moved one).
#[must_use]
pub fn planning_goal(problem: &Problem, hinges: &[Hinge]) -> Vec<PlanarPose> {
    goal_on_hinges(&problem.goal, hinges, 0.5 * problem.tolerance.position_m)
}

/// The boxes `i` for which `keep(i, d)` holds, `d` being box `i`'s distance from `to[i]` at
/// `from[i]` in the planner's metric (`sqrt(dx^2 + dy^2 + (w dtheta)^2)`, `w` in m/rad),
/// farthest first (ties in id order). `from`, `to` and `sizes` have one entry per box.
fn farthest_first(
    from: &[PlanarPose],
    to: &[PlanarPose],
    sizes: &[crate::push::BoxSize],
    w: f64,
    keep: impl Fn(usize, f64) -> bool,
) -> Vec<usize> {
    let mut away: Vec<(usize, f64)> = (0..sizes.len())
        .map(|i| {
            let (e, a) = pose_error(&from[i], &to[i], sizes[i]);
            (i, e.hypot(w * a))
        })
        .filter(|&(i, d)| keep(i, d))
        .collect();
    // Stable: ties keep the id order.
    away.sort_by(|x, y| y.1.total_cmp(&x.1));
    away.into_iter().map(|(i, _)| i).collect()
}

/// A plan of the one push `step` from `start` (a push of [`toward_goal`]).
fn one_push_plan(start: &[PlanarPose], step: PlanStep) -> Plan {
    Plan {
        start: start.to_vec(),
        steps: vec![step],
        stats: crate::problem::PlanStats::default(),
    }
}

/// Why the run ended.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "reason", rename_all = "snake_case")]
pub enum StopReason {
    /// Every box within the tolerance of its goal.
    Success,
    /// [`ExecConfig::max_pushes`] spent.
    PushBudget,
    /// The planner found no plan, or no push made progress.
    NoPlan {
        /// Why.
        message: String,
    },
    /// A box was not seen.
    LostBox {
        /// Which.
        id: usize,
    },
    /// A hardware fault, or an observation the executor cannot use (wrong length, not finite).
    Fault {
        /// What.
        message: String,
    },
    /// The world stopped the run.
    Stopped {
        /// Why.
        message: String,
    },
}

/// What became of one box.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BoxOutcome {
    /// Box id.
    pub id: usize,
    /// Its last observed pose.
    pub final_pose: PlanarPose,
    /// Distance from its goal, m.
    pub final_error_m: f64,
    /// Orientation error modulo its symmetry, rad.
    pub final_error_rad: f64,
    /// Pushes it received.
    pub pushes: u32,
    /// Learned `alpha1` (`None` without force feedback).
    pub alpha1: Option<f64>,
    /// Learned `alpha2`.
    pub alpha2: Option<f64>,
    /// Learned `c`, m.
    pub c_m: f64,
    /// Its standard deviation, m.
    pub c_std_m: Option<f64>,
    /// Position error of the prediction of its last push, m (`None`: never pushed).
    pub prediction_error_m: Option<f64>,
    /// One record per push it learned from.
    pub learning: Vec<PushRecord>,
}

/// One executed push.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ExecutedPush {
    /// Push number, from 1.
    pub index: u32,
    /// Which box.
    pub box_id: usize,
    /// The push as executed (computed from the OBSERVED pose).
    pub step: PlanStep,
    /// The observed configuration before it.
    pub before: Vec<PlanarPose>,
    /// The observed configuration after it.
    pub after: Vec<PlanarPose>,
    /// The pushed box's predicted pose after it.
    pub predicted: PlanarPose,
    /// Whether the observation after it was too far from the plan, so the plan was dropped.
    pub replanned: bool,
}

/// The record of a run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ExecReport {
    /// `reason == Success`.
    pub success: bool,
    /// Why it ended.
    pub reason: StopReason,
    /// Pushes executed.
    pub pushes: u32,
    /// Plans dropped and recomputed (drift, a refused push, a plan used up short of the goal).
    pub replans: u32,
    /// The first observation (empty if there was none).
    pub first_observation: Vec<PlanarPose>,
    /// The last usable observation.
    pub final_observation: Vec<PlanarPose>,
    /// Every plan computed, in order.
    pub plans: Vec<Plan>,
    /// Every push executed.
    pub history: Vec<ExecutedPush>,
    /// Per box.
    pub boxes: Vec<BoxOutcome>,
    /// Per hinged pair the run pushed: what its own filter learned.
    #[serde(default)]
    pub pairs: Vec<PairLearned>,
    /// When the run ended because the planner found no plan: that planning problem, whole, so
    /// it can be planned again outside the run ([`PlanningCase::replan`], `slp bench plan
    /// --case`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub failed_planning: Option<Box<PlanningCase>>,
}

/// One call of the executor's planner ([`plan_retrying`]) with everything it was given: the
/// problem from the configuration observed at the time, the hinges with the parameters and bend
/// limits they had, the frozen models, the pushes the arm had refused, the planner's settings
/// and its preference for shorter plans. The reach itself is the caller's (the executor is
/// generic over it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanningCase {
    /// The problem, from the observed configuration.
    pub problem: Problem,
    /// The hinges planned with.
    pub hinges: Vec<Hinge>,
    /// One frozen model per box.
    pub models: Vec<PlanningModel>,
    /// Banned pushes (the arm refused them, or their outcome was an outlier), pusher path start
    /// and end (banned again within 5 mm of both).
    pub refused_paths_m: Vec<([f64; 2], [f64; 2])>,
    /// The planner's settings, seed included.
    pub rrt: RrtConfig,
    /// `prefer_steps` of [`plan_retrying`].
    pub prefer_steps: usize,
}

impl PlanningCase {
    /// Plans the case again with `reach` (and the refused pushes) and the case's settings,
    /// `rrt.seed` replaced by `seed` when given: with the reach the run had and no seed, the
    /// same result as in the run (the planner is deterministic for a seed).
    ///
    /// # Errors
    /// As [`plan_retrying`].
    pub fn replan(
        &self,
        reach: &(impl Reach + ?Sized),
        seed: Option<u64>,
        stop: &dyn Fn() -> bool,
    ) -> Result<Plan, PlanError> {
        let banned = Banned {
            inner: reach,
            paths: self.refused_paths_m.clone(),
            outliers: Vec::new(),
        };
        let rrt = RrtConfig {
            seed: seed.unwrap_or(self.rrt.seed),
            ..self.rrt
        };
        plan_retrying(
            &self.problem,
            &self.hinges,
            &self.models,
            &banned,
            &rrt,
            self.prefer_steps,
            stop,
        )
    }
}

/// What a hinged pair's filter ([`PairEkf`]) learned from the pushes of its members.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PairLearned {
    /// The pair's boxes `[a, b]`.
    pub boxes: [usize; 2],
    /// Each box's `c`, m (in the order of `boxes`).
    pub c_m: [f64; 2],
    /// Their standard deviations, m.
    pub c_std_m: [f64; 2],
    /// Box `b`'s friction load over box `a`'s (`alpha1_b / alpha1_a`), which decides how the
    /// pair bends.
    pub load_ratio: f64,
    /// One standard deviation of its logarithm.
    pub ln_load_ratio_std: f64,
    /// Pushes of the pair learned from.
    pub pushes: usize,
}

/// What the executor did, reported after each push and replan ([`Progress::event`]). Its
/// `Display` is the progress text of a log line.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum ExecEvent {
    /// The members' headings of a hinged pair were read again (a half or quarter turn, which
    /// the camera cannot tell apart) to fit their hinge: the prediction had picked a flipped
    /// reading.
    HeadingsMended {
        /// The pair's boxes.
        boxes: [usize; 2],
    },
    /// An exploratory push before the first plan (a box with a close neighbour, turned so a
    /// hinge would show).
    Explored {
        /// Push number, from 1.
        push: u32,
        /// The box pushed.
        box_id: usize,
        /// The neighbour distance that made it a candidate, m.
        neighbour_m: f64,
        /// Hinges the detector reported after it and the executor adopted.
        hinges_found: Vec<[usize; 2]>,
    },
    /// A hinge the observation contradicts (its anchor's images in the two boxes too far
    /// apart) was dropped with its pair filter.
    HingeDropped {
        /// The pair's boxes.
        boxes: [usize; 2],
        /// The distance between the anchor's images, m.
        gap_m: f64,
    },
    /// After an earlier "no plan": one more push toward the goal, without planning.
    TowardGoal {
        /// The box pushed.
        box_id: usize,
    },
    /// A new plan.
    Planned {
        /// Its pushes.
        pushes: usize,
    },
    /// The planner found no plan; one push toward the goal is made instead.
    NoPlanTowardGoal {
        /// The planner's error.
        error: PlanError,
        /// The box pushed.
        box_id: usize,
    },
    /// No push brings the plan's box closer to its planned pose: replan.
    NoCloserPush {
        /// The box farthest from its planned pose.
        box_id: usize,
    },
    /// The arm refused a push: its path is banned, replan.
    Refused {
        /// The box the push was for.
        box_id: usize,
        /// The arm's reason.
        reason: String,
    },
    /// A push was executed, observed and learned from.
    Pushed {
        /// Push number, from 1.
        push: u32,
        /// The box pushed.
        box_id: usize,
        /// Distance of its observed end from the prediction, m.
        error_m: f64,
        /// Heading error of the prediction, rad.
        error_rad: f64,
        /// What was learned.
        learning: Learning,
        /// Whether the observation left the plan, so it is replanned.
        off_plan: bool,
        /// Hinges the detector reported after it and the executor adopted (the plan is dropped
        /// to replan with them).
        hinges_found: Vec<[usize; 2]>,
    },
}

/// What a push taught the models ([`ExecEvent::Pushed`]).
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum Learning {
    /// The box's model (or its pair's filter) learned from it.
    Learned,
    /// The outcome is far outside anything a push does: not learned from.
    Outlier,
    /// The estimator could not use it.
    NotLearned,
    /// A hinged member: the pair's filter learned from both members.
    Pair {
        /// The partner box.
        partner: usize,
        /// The pair's boxes, in its filter's order.
        boxes: [usize; 2],
        /// Each box's learned `c`, m (in the order of `boxes`).
        c_m: [f64; 2],
        /// The partner's friction load over the pushed box's.
        partner_load_ratio: f64,
    },
}

impl ExecEvent {
    /// The text of a list of adopted hinges (`verb`: "plan" or "replan").
    fn hinges_text(f: &mut fmt::Formatter<'_>, found: &[[usize; 2]], verb: &str) -> fmt::Result {
        for [a, c] in found {
            write!(f, "; a hinge between boxes {a} and {c}: {verb} with it")?;
        }
        Ok(())
    }
}

impl fmt::Display for ExecEvent {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::HeadingsMended { boxes: [a, c] } => write!(
                f,
                "the headings of boxes {a} and {c} read again to fit their hinge (the prediction had picked a flipped one)"
            ),
            Self::Explored {
                push,
                box_id,
                neighbour_m,
                hinges_found,
            } => {
                write!(
                    f,
                    "push {push}: exploratory push of box {box_id} (a neighbour within {:.0} mm)",
                    neighbour_m * 1e3
                )?;
                Self::hinges_text(f, hinges_found, "plan")
            }
            Self::HingeDropped {
                boxes: [a, c],
                gap_m,
            } => write!(
                f,
                "the hinge between boxes {a} and {c} is dropped: its anchor's images are {:.1} mm apart",
                gap_m * 1e3
            ),
            Self::TowardGoal { box_id } => {
                write!(f, "one more push of box {box_id} toward the goal")
            }
            Self::Planned { pushes } => write!(f, "planned {pushes} pushes"),
            Self::NoPlanTowardGoal { error, box_id } => {
                write!(f, "{error}; one push of box {box_id} toward the goal")
            }
            Self::NoCloserPush { box_id } => write!(
                f,
                "no push brings box {box_id} closer to its planned pose: replan"
            ),
            Self::Refused { box_id, reason } => {
                write!(
                    f,
                    "the arm refused a push of box {box_id} ({reason}): replan"
                )
            }
            Self::Pushed {
                push,
                box_id,
                error_m,
                error_rad,
                learning,
                off_plan,
                hinges_found,
            } => {
                write!(
                    f,
                    "push {push} of box {box_id}: {:.1} mm, {:.1} deg from its prediction",
                    error_m * 1e3,
                    error_rad.to_degrees(),
                )?;
                learning.text(f, *box_id)?;
                if *off_plan {
                    write!(f, "; off the plan: replan")?;
                }
                Self::hinges_text(f, hinges_found, "replan")
            }
        }
    }
}

impl Learning {
    /// The text after a push of box `b`'s line.
    fn text(&self, f: &mut fmt::Formatter<'_>, b: usize) -> fmt::Result {
        match self {
            Self::Learned => Ok(()),
            Self::Outlier => write!(f, ", an outlier: not learned"),
            Self::NotLearned => write!(f, ", not learned"),
            Self::Pair {
                partner: o,
                boxes: k,
                c_m,
                partner_load_ratio,
            } => write!(
                f,
                ", learned with box {o}: c {:.1} mm (box {}), {:.1} mm (box {}), \
                 box {o}'s friction load {:.2} times box {b}'s",
                c_m[0] * 1e3,
                k[0],
                c_m[1] * 1e3,
                k[1],
                partner_load_ratio
            ),
        }
    }
}

/// Progress after each push and replan, for a UI or a log: the run's counts and errors at the
/// time, and what happened.
#[derive(Debug, Clone, PartialEq)]
pub struct Progress {
    /// Pushes so far.
    pub pushes: u32,
    /// The budget.
    pub max_pushes: u32,
    /// Replans so far.
    pub replans: u32,
    /// Per box: distance from the goal, m, and orientation error, rad.
    pub errors: Vec<(f64, f64)>,
    /// Per box: the learned `c`, m.
    pub c_m: Vec<f64>,
    /// What just happened.
    pub event: ExecEvent,
}

impl Progress {
    /// What just happened, as text ([`ExecEvent`]'s `Display`).
    #[must_use]
    pub fn message(&self) -> String {
        self.event.to_string()
    }
}

/// A reach that also refuses the banned pushes (same start and end within 5 mm): those the arm
/// refused, and those whose outcome was an outlier twice.
struct Banned<'a, R: Reach + ?Sized> {
    inner: &'a R,
    paths: Vec<([f64; 2], [f64; 2])>,
    /// Pushes whose outcome was an outlier once.
    outliers: Vec<([f64; 2], [f64; 2])>,
}

/// Whether pusher paths from `a` to `z` and from `b` to `y` count as the same push.
fn same_push((a, z): ([f64; 2], [f64; 2]), (b, y): ([f64; 2], [f64; 2])) -> bool {
    let near = |p: [f64; 2], q: [f64; 2]| (p[0] - q[0]).hypot(p[1] - q[1]) < 0.005;
    near(a, b) && near(z, y)
}

impl<R: Reach + ?Sized> Banned<'_, R> {
    /// Records a push whose outcome was an outlier; the second time the same push is one (from
    /// the same place: the box did not move, or the world answered it the same way), it is
    /// banned.
    fn outlier(&mut self, push: ([f64; 2], [f64; 2])) {
        if self.outliers.iter().any(|o| same_push(*o, push)) {
            self.paths.push(push);
        } else {
            self.outliers.push(push);
        }
    }
}

impl<R: Reach + ?Sized> Reach for Banned<'_, R> {
    fn reachable(&self, path_m: &[[f64; 2]]) -> bool {
        let (Some(first), Some(last)) = (path_m.first(), path_m.last()) else {
            return false;
        };
        self.inner.reachable(path_m) && !self.paths.iter().any(|p| same_push(*p, (*first, *last)))
    }
}

/// Observes and checks the answer, looking again (up to `attempts` looks) while a box is
/// missing or the world could not observe.
fn observe_checked<W: World + ?Sized>(
    world: &mut W,
    n: usize,
    attempts: u32,
) -> Result<Vec<PlanarPose>, StopReason> {
    let mut attempt = 1;
    loop {
        let retryable = match world.observe() {
            Ok(seen) => match check_observation(seen, n) {
                Err(StopReason::LostBox { id }) => StopReason::LostBox { id },
                other => return other,
            },
            Err(WorldError::Refused(message)) => StopReason::Fault {
                message: format!("no observation after {attempt} looks: {message}"),
            },
            Err(e) => return Err(world_stop(e)),
        };
        if attempt >= attempts {
            return Err(retryable);
        }
        attempt += 1;
    }
}

/// Checks one observation of `n` boxes.
fn check_observation(
    seen: Vec<Option<PlanarPose>>,
    n: usize,
) -> Result<Vec<PlanarPose>, StopReason> {
    if seen.len() != n {
        return Err(StopReason::Fault {
            message: format!("the observation has {} entries for {n} boxes", seen.len()),
        });
    }
    let mut out = Vec::with_capacity(n);
    for (id, p) in seen.into_iter().enumerate() {
        let Some(p) = p else {
            return Err(StopReason::LostBox { id });
        };
        if !p.is_finite() {
            return Err(StopReason::Fault {
                message: format!(
                    "bad observation: box {id} at ({}, {}, {}) is not finite",
                    p.x_m, p.y_m, p.theta_rad
                ),
            });
        }
        out.push(p);
    }
    Ok(out)
}

/// Reads each box's observed heading in the axes closest to the expected one: adds the
/// multiple of the camera's ambiguity (a half turn for a rectangle, whose image is the same
/// turned by pi; a quarter turn for a near-square box, whose "length" and "breadth" a camera
/// measuring sides to a few millimetres may swap between frames) that brings it nearest to the
/// expected heading. The expected one carries the predicted rotation of the push, so only the
/// prediction's error must stay below half the ambiguity; the sizes the robot keeps for the box
/// stay the ones it measured first. Square within the default
/// [`ExecTuning::ambiguous_sides_fraction`].
#[must_use]
pub fn disambiguate_axes(
    seen: Vec<PlanarPose>,
    expected: &[PlanarPose],
    sizes: &[BoxSize],
) -> Vec<PlanarPose> {
    ExecTuning::default().disambiguate_axes(seen, expected, sizes)
}

impl ExecTuning {
    /// [`disambiguate_axes`] with this tuning's [`Self::ambiguous_sides_fraction`].
    #[must_use]
    pub fn disambiguate_axes(
        &self,
        mut seen: Vec<PlanarPose>,
        expected: &[PlanarPose],
        sizes: &[BoxSize],
    ) -> Vec<PlanarPose> {
        for ((p, e), s) in seen.iter_mut().zip(expected).zip(sizes) {
            let step = self.heading_step(s);
            let k = ((e.theta_rad - p.theta_rad) / step).round();
            if k.is_finite() {
                p.theta_rad += k * step;
            }
        }
        seen
    }

    /// The turn after which the camera sees a box the same: a quarter turn for a square (sides
    /// within [`Self::ambiguous_sides_fraction`]), else a half turn.
    fn heading_step(&self, s: &BoxSize) -> f64 {
        let long = s.length_m.max(s.width_m);
        if (s.length_m - s.width_m).abs() < self.ambiguous_sides_fraction * long {
            std::f64::consts::FRAC_PI_2
        } else {
            std::f64::consts::PI
        }
    }

    /// Picks, for the members of each hinge in `hinges` whose anchor images `seen` puts more
    /// than [`START_ANCHOR_TOLERANCE_M`] apart, the readings of their headings (a rectangle's up
    /// to a half turn, a square's up to a quarter turn, as [`disambiguate_axes`]) that bring the
    /// images within it, the closest such pair of readings. The camera cannot tell those
    /// readings apart, and a reading picked by the prediction alone flips a member whose turn
    /// was mispredicted by over a quarter turn: its anchor image then lands on the far end of
    /// the box, and learning from it drives the pair's load ratio to nothing. Returns the
    /// hinges mended. Hinges that no reading mends are left for the caller.
    fn mend_headings_on_hinges(
        &self,
        seen: &mut [PlanarPose],
        hinges: &[Hinge],
        sizes: &[BoxSize],
    ) -> Vec<[usize; 2]> {
        let step = |s: &BoxSize| self.heading_step(s);
        let mut mended = Vec::new();
        for h in hinges {
            let [a, c] = h.boxes;
            let (Some(&pa), Some(&pc), Some(sa), Some(sc)) =
                (seen.get(a), seen.get(c), sizes.get(a), sizes.get(c))
            else {
                continue;
            };
            let gap = h.pair.anchor_gap_m(&[pa, pc]);
            if gap <= START_ANCHOR_TOLERANCE_M || !gap.is_finite() {
                continue;
            }
            let (ka, kc) = (
                (std::f64::consts::TAU / step(sa)).round() as i32,
                (std::f64::consts::TAU / step(sc)).round() as i32,
            );
            let mut best: Option<(f64, PlanarPose, PlanarPose)> = None;
            for i in 0..ka {
                for j in 0..kc {
                    let qa =
                        PlanarPose::new(pa.x_m, pa.y_m, pa.theta_rad + f64::from(i) * step(sa));
                    let qc =
                        PlanarPose::new(pc.x_m, pc.y_m, pc.theta_rad + f64::from(j) * step(sc));
                    let g = h.pair.anchor_gap_m(&[qa, qc]);
                    if g <= START_ANCHOR_TOLERANCE_M && best.is_none_or(|(bg, _, _)| g < bg) {
                        best = Some((g, qa, qc));
                    }
                }
            }
            if let Some((_, qa, qc)) = best {
                seen[a] = qa;
                seen[c] = qc;
                mended.push(h.boxes);
            }
        }
        mended
    }
}

fn world_stop(e: WorldError) -> StopReason {
    match e {
        WorldError::Fault(m) | WorldError::Refused(m) => StopReason::Fault { message: m },
        WorldError::Stopped(m) => StopReason::Stopped { message: m },
    }
}

/// What the executor has gathered so far: the models, the observations, the counts.
struct Run<M> {
    n: usize,
    models: Vec<M>,
    records: Vec<Vec<PushRecord>>,
    box_pushes: Vec<u32>,
    pushes: u32,
    replans: u32,
    first: Vec<PlanarPose>,
    obs: Vec<PlanarPose>,
    plans: Vec<Plan>,
    history: Vec<ExecutedPush>,
    /// Each pushed hinged pair's own filter, by its boxes.
    pairs: Vec<([usize; 2], PairEkf)>,
    /// The planning problem the run ended on, when it did.
    failed_planning: Option<Box<PlanningCase>>,
}

impl<M: ExecModel> Run<M> {
    /// Every configuration observed so far: the first, then the one after each push.
    fn seen(&self) -> Vec<&[PlanarPose]> {
        std::iter::once(self.first.as_slice())
            .chain(self.history.iter().map(|h| h.after.as_slice()))
            .collect()
    }

    /// Each model's viscous parameters, by box.
    fn params(&self) -> Vec<Viscous> {
        self.models.iter().map(ExecModel::viscous).collect()
    }

    fn errors(&self, task: &Problem) -> Vec<(f64, f64)> {
        self.obs
            .iter()
            .zip(&task.goal)
            .zip(&task.sizes)
            .map(|((p, g), s)| pose_error(p, g, *s))
            .collect()
    }

    fn progress(&self, task: &Problem, cfg: &ExecConfig, event: ExecEvent) -> Progress {
        Progress {
            pushes: self.pushes,
            max_pushes: cfg.max_pushes,
            replans: self.replans,
            errors: self.errors(task),
            c_m: self.models.iter().map(|m| m.estimate().c_m).collect(),
            event,
        }
    }

    /// Each model frozen for one planning round with `rrt`.
    fn freeze(&self, task: &Problem, rrt: &RrtConfig) -> Result<Vec<PlanningModel>, PlannerError> {
        self.models
            .iter()
            .zip(&task.sizes)
            .map(|(m, s)| m.freeze(*s, rrt))
            .collect()
    }

    fn report(self, task: &Problem, reason: StopReason) -> ExecReport {
        let errors = if self.obs.len() == self.n {
            self.errors(task)
        } else {
            Vec::new()
        };
        let boxes = (0..self.n)
            .zip(self.models.iter().zip(self.records))
            .map(|(id, (m, learning))| {
                let est = m.estimate();
                let (final_pose, (e, a)) = match (self.obs.get(id), errors.get(id)) {
                    (Some(p), Some(err)) => (*p, *err),
                    _ => (
                        PlanarPose::new(f64::NAN, f64::NAN, f64::NAN),
                        (f64::NAN, f64::NAN),
                    ),
                };
                BoxOutcome {
                    id,
                    final_pose,
                    final_error_m: e,
                    final_error_rad: a,
                    pushes: self.box_pushes.get(id).copied().unwrap_or(0),
                    alpha1: est.alpha1,
                    alpha2: est.alpha2,
                    c_m: est.c_m,
                    c_std_m: est.c_std_m,
                    prediction_error_m: learning.last().map(|r| r.prediction_error_m),
                    learning,
                }
            })
            .collect();
        ExecReport {
            success: reason == StopReason::Success,
            reason,
            pushes: self.pushes,
            replans: self.replans,
            first_observation: self.first,
            final_observation: self.obs,
            plans: self.plans,
            history: self.history,
            boxes,
            pairs: self
                .pairs
                .iter()
                .map(|(k, f)| {
                    let e = f.estimate();
                    PairLearned {
                        boxes: *k,
                        c_m: e.c_m,
                        c_std_m: e.c_std_m,
                        load_ratio: e.alpha1_ratio,
                        ln_load_ratio_std: e.ln_ratio_std,
                        pushes: f.pushes,
                    }
                })
                .collect(),
            failed_planning: self.failed_planning,
        }
    }
}

/// A hinge as a detector reports it: the two boxes and the anchor in the world, at the
/// observation the detector was last given.
pub type ReportedHinge = ([usize; 2], [f64; 2]);

/// A hinge detector fed one observation at a time ([`ExecutorBuilder::detector`]).
pub type Detect<'a> = dyn FnMut(&[PlanarPose]) -> Vec<ReportedHinge> + 'a;

/// [`ExecTuning::hinge_at`] with the default tuning.
#[must_use]
pub fn hinge_at(
    obs: &[PlanarPose],
    seen: &[&[PlanarPose]],
    boxes: [usize; 2],
    anchor: [f64; 2],
    task: &Problem,
    params: [Viscous; 2],
) -> Option<Hinge> {
    ExecTuning::default().hinge_at(obs, seen, boxes, anchor, task, params)
}

impl ExecTuning {
    /// The bends of `[a, b]` in the observed configurations `seen` (unwrapped around `bend`),
    /// with the goal's bend: their hull grown by [`Self::seen_bend_slack_rad`].
    fn seen_bend_hull(
        &self,
        seen: &[&[PlanarPose]],
        goal: &[PlanarPose],
        [a, b]: [usize; 2],
        bend: f64,
    ) -> [f64; 2] {
        let near = |x: f64| bend + slp_hal::math::wrap_angle(x - bend);
        let mut hull = [bend, bend];
        let goal_bend = (goal.len() > a.max(b)).then(|| goal[b].theta_rad - goal[a].theta_rad);
        let bends = seen
            .iter()
            .filter(|c| c.len() > a.max(b))
            .map(|c| c[b].theta_rad - c[a].theta_rad)
            .chain(goal_bend);
        for x in bends.filter(|x| x.is_finite()).map(near) {
            hull = [hull[0].min(x), hull[1].max(x)];
        }
        [
            hull[0] - self.seen_bend_slack_rad,
            hull[1] + self.seen_bend_slack_rad,
        ]
    }

    /// The hinge between boxes `a` and `b` as the executor plans with it: the pair built at the
    /// observation `obs` with the anchor `anchor` (world) and the members' models `params`,
    /// with the bend limits of [`Self::detected_bend_limits`] (the seen bends in `seen`, the
    /// goal `task.goal`). `None` when the pair cannot be built (ids or slices that do not fit,
    /// footprints that already collide at the observed bend).
    #[must_use]
    pub fn hinge_at(
        &self,
        obs: &[PlanarPose],
        seen: &[&[PlanarPose]],
        [a, b]: [usize; 2],
        anchor: [f64; 2],
        task: &Problem,
        params: [Viscous; 2],
    ) -> Option<Hinge> {
        let n = task.sizes.len();
        if a >= n || b >= n || a == b || obs.len() != n {
            return None;
        }
        let Ok(pair) = HingedPair::from_world_anchor(
            [obs[a], obs[b]],
            anchor,
            [task.sizes[a], task.sizes[b]],
            params,
        ) else {
            return None;
        };
        let range = self.detected_bend_limits(&pair, obs, seen, [a, b], task)?;
        Some(Hinge {
            boxes: [a, b],
            pair: pair.with_bend_limits(range),
        })
    }

    /// The bend limits of a detected hinge `[a, b]` modelled by `pair`, at the observation
    /// `obs`: the range about the observed bend that keeps [`Self::detected_bend_margin_m`]
    /// between the modelled footprints (no margin if the boxes are closer than that), cut to the
    /// hull of the bends in `seen` and the goal's (grown by [`Self::seen_bend_slack_rad`]). A
    /// bend the camera has seen is one the real pair reaches with its boxes apart, while the
    /// modelled footprints (the camera's, a millimetre or two short) and anchor (the detector's)
    /// can put the modelled gap several millimetres off the real one. `None` when the
    /// footprints collide at the observed bend.
    #[must_use]
    pub fn detected_bend_limits(
        &self,
        pair: &HingedPair,
        obs: &[PlanarPose],
        seen: &[&[PlanarPose]],
        [a, b]: [usize; 2],
        task: &Problem,
    ) -> Option<BendRange> {
        let (pa, pb) = (obs.get(a)?, obs.get(b)?);
        let bend = pb.theta_rad - pa.theta_rad;
        let range = pair
            .bend_range(bend, self.detected_bend_margin_m)
            .or_else(|_| pair.bend_range(bend, 0.0))
            .ok()?;
        let [lo, hi] = self.seen_bend_hull(seen, &task.goal, [a, b], bend);
        Some(match range {
            BendRange::Free => BendRange::Limited {
                lo_rad: lo,
                hi_rad: hi,
            },
            BendRange::Limited { lo_rad, hi_rad } => BendRange::Limited {
                lo_rad: lo_rad.max(lo),
                hi_rad: hi_rad.min(hi),
            },
        })
    }

    /// Grows the bend limits of the detected hinges `known` to the bends seen since they were
    /// adopted ([`Self::detected_bend_limits`] at the observation `obs`, the configurations seen
    /// so far `seen`): a model that locks short of a bend the camera has seen mispredicts every
    /// push that bends the pair further, and a plan from it starts outside its own limits. A
    /// hinge whose footprints collide at the observed bend keeps its limits.
    fn grow_seen_bends(
        &self,
        known: &mut [Hinge],
        obs: &[PlanarPose],
        seen: &[&[PlanarPose]],
        task: &Problem,
    ) {
        for h in known {
            if let Some(range) = self.detected_bend_limits(&h.pair, obs, seen, h.boxes, task) {
                h.pair = h.pair.with_bend_limits(range);
            }
        }
    }

    /// Adds the hinges of `reported` that are new and usable to `known`, built at the
    /// observation `obs` with the viscous parameters `params` of the boxes' models and the bend
    /// limits of the configurations seen so far `seen` ([`Self::hinge_at`]); the boxes of those
    /// added. A hinge on a box already hinged (a chain) is not used: the planner handles one
    /// hinge per box.
    fn adopt_hinges(
        &self,
        known: &mut Vec<Hinge>,
        reported: &[ReportedHinge],
        obs: &[PlanarPose],
        seen: &[&[PlanarPose]],
        params: &[Viscous],
        task: &Problem,
    ) -> Vec<[usize; 2]> {
        let mut added = Vec::new();
        for &([a, b], anchor) in reported {
            if a.max(b) >= params.len()
                || !anchor.iter().all(|v| v.is_finite())
                || known
                    .iter()
                    .any(|h| h.boxes.contains(&a) || h.boxes.contains(&b))
            {
                continue;
            }
            let Some(hinge) =
                self.hinge_at(obs, seen, [a, b], anchor, task, [params[a], params[b]])
            else {
                continue;
            };
            known.push(hinge);
            added.push([a, b]);
        }
        added
    }

    /// Whether every box of `a` is within the replanning thresholds of `cfg` of `b`; a member
    /// of one of `hinges` within [`Self::hinged_replan_factor`] times them.
    fn close(
        &self,
        task: &Problem,
        cfg: &ExecConfig,
        hinges: &[Hinge],
        a: &[PlanarPose],
        b: &[PlanarPose],
    ) -> bool {
        a.iter()
            .zip(b)
            .zip(&task.sizes)
            .enumerate()
            .all(|(i, ((p, q), s))| {
                let f = if hinges.iter().any(|h| h.boxes.contains(&i)) {
                    self.hinged_replan_factor
                } else {
                    1.0
                };
                let (e, r) = pose_error(p, q, *s);
                e <= f * cfg.replan_position_m && r <= f * cfg.replan_angle_rad
            })
    }
}

/// Where an [`Executor`] is ([`Executor::phase`]): what its next [`Executor::step`] does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum Phase {
    /// Make the first observation (and give it to the hinge detector).
    Observe,
    /// Make an exploratory push before the first plan (with a hinge detector only).
    Explore,
    /// Check whether the run is over, refresh the hinges and pick the plan to follow
    /// (planning when there is none).
    Plan,
    /// Push toward the plan's next configuration.
    Push,
    /// Observe the push's outcome and learn from it.
    Learn,
    /// Drop the plan and count the replan.
    Replan,
    /// The run is over; [`Executor::finish`] gives the report.
    Stopped,
}

/// What one [`Executor::step`] did.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum Step {
    /// Something happened: the next event, in order (the world was not touched by this step).
    Progress(Progress),
    /// One phase was carried out; the executor is now in this one.
    Moved(Phase),
    /// The run is over ([`Executor::finish`]).
    Finished,
}

/// The plan being followed: the index of its next step, and whether no push happened since it
/// was made.
type Current = (Plan, usize, bool);

/// One planning round: what the plan phase found, for the push phase.
struct Round {
    problem: Problem,
    rrt: RrtConfig,
    frozen: Vec<PlanningModel>,
    /// The known hinges with their current parameters.
    live: Vec<Hinge>,
    plan: Plan,
    k: usize,
    fresh: bool,
}

/// A push the world executed, for the learn phase.
struct Pushed {
    round: Round,
    step: PlanStep,
    /// The plan's configuration the push aimed at.
    target: Vec<PlanarPose>,
    feedback: PushFeedback,
}

/// The executor's state: the phase and what it carries from the phase before.
enum State {
    Observe,
    Explore {
        k: usize,
        crowded: Vec<usize>,
    },
    Plan,
    Push(Box<Round>),
    Learn(Box<Pushed>),
    Replan {
        idle: bool,
        event: Option<ExecEvent>,
    },
    Stopped(StopReason),
}

impl State {
    fn phase(&self) -> Phase {
        match self {
            Self::Observe => Phase::Observe,
            Self::Explore { .. } => Phase::Explore,
            Self::Plan => Phase::Plan,
            Self::Push(_) => Phase::Push,
            Self::Learn(_) => Phase::Learn,
            Self::Replan { .. } => Phase::Replan,
            Self::Stopped(_) => Phase::Stopped,
        }
    }
}

/// Makes an [`Executor`] ([`Executor::builder`]).
pub struct ExecutorBuilder<'a, R: Reach + ?Sized, M = LearnedViscous> {
    task: &'a Problem,
    reach: &'a R,
    hinges: Vec<Hinge>,
    detect: Option<Box<Detect<'a>>>,
    cfg: ExecConfig,
    model: PhantomData<fn() -> M>,
}

impl<'a, R: Reach + ?Sized, M: ExecModel> ExecutorBuilder<'a, R, M> {
    /// Known hinges (from the scenario or an earlier detection): every plan and every push
    /// treats a hinged pair as one articulated object ([`crate::rrt::plan_hinged`],
    /// [`steer_hinged`]), predicted with the hinge's pair model whose viscous parameters come
    /// from the pair's own filter once it has learned, else from the two boxes' models (the
    /// anchor and the bend limits as given). Default: none.
    #[must_use]
    pub fn hinges(mut self, hinges: &[Hinge]) -> Self {
        self.hinges = hinges.to_vec();
        self
    }

    /// Learns the hinges on the way: `detect` is given the first observation and the
    /// observation after every push (in order, one call each; a hinge detector fed frame by
    /// frame) and returns every hinge it believes in so far. A reported hinge between two boxes
    /// not yet in one becomes a [`Hinge`] at once ([`ExecTuning::hinge_at`] with the latest
    /// observed poses and the boxes' learned models, bend limits grown to every bend seen
    /// later), and the plan is dropped, so the next push is planned with it. With a detector,
    /// boxes with a close neighbour get exploratory pushes before the first plan
    /// ([`ExecTuning::explore_pushes`]). Default: no detector.
    #[must_use]
    pub fn detector(
        mut self,
        detect: impl FnMut(&[PlanarPose]) -> Vec<ReportedHinge> + 'a,
    ) -> Self {
        self.detect = Some(Box::new(detect));
        self
    }

    /// The loop's settings. Default: [`ExecConfig::default`].
    #[must_use]
    pub fn config(mut self, cfg: &ExecConfig) -> Self {
        self.cfg = *cfg;
        self
    }

    /// The motion model each box learns ([`ExecModel::for_box`] with
    /// [`ExecConfig::estimator`]). Default: [`LearnedViscous`].
    #[must_use]
    pub fn model<N: ExecModel>(self) -> ExecutorBuilder<'a, R, N> {
        ExecutorBuilder {
            task: self.task,
            reach: self.reach,
            hinges: self.hinges,
            detect: self.detect,
            cfg: self.cfg,
            model: PhantomData,
        }
    }

    /// The executor, in [`Phase::Observe`]. A model that cannot be made for a box ends the run
    /// at the first step ([`StopReason::NoPlan`]).
    #[must_use]
    pub fn build(self) -> Executor<'a, R, M> {
        let task = self.task;
        let n = task.sizes.len();
        let mut models = Vec::with_capacity(n);
        let mut model_error = None;
        for (i, s) in task.sizes.iter().enumerate() {
            match M::for_box(self.cfg.estimator, *s, self.cfg.mass_guess_kg) {
                Ok(m) => models.push(m),
                Err(e) => {
                    model_error.get_or_insert(format!("box {i}: {e}"));
                }
            }
        }
        Executor {
            task,
            cfg: self.cfg,
            banned: Banned {
                inner: self.reach,
                paths: Vec::new(),
                outliers: Vec::new(),
            },
            detect: self.detect,
            known: self.hinges,
            run: Run {
                n,
                models,
                records: vec![Vec::new(); n],
                box_pushes: vec![0; n],
                pushes: 0,
                replans: 0,
                first: Vec::new(),
                obs: Vec::new(),
                plans: Vec::new(),
                history: Vec::new(),
                pairs: Vec::new(),
                failed_planning: None,
            },
            model_error,
            refused: 0,
            idle_replans: 0,
            current: None,
            greedy: false,
            state: State::Observe,
            pending: VecDeque::new(),
        }
    }
}

/// The execution loop (paper IV-C) as a state machine (see the module's documentation):
/// stepped against a [`World`] until every box of the task is within its tolerance or a
/// [`StopReason`] ends it. The task's `start` is ignored: the first observation replaces it.
///
/// Each push is one round of plan, push and learn, so at most [`ExecConfig::max_pushes`]
/// pushes; replanning without a push in between is bounded too
/// ([`ExecTuning::max_idle_replans`] in a row end the run with [`StopReason::NoPlan`]).
///
/// ```
/// use slp_hal::PlanarPose;
/// use slp_planner::executor::{Executor, PushFeedback, World, WorldError};
/// use slp_planner::{Anywhere, BoxSize, PlanStep, Problem, Table, Tolerance};
///
/// /// A world whose box is already at its goal.
/// struct Done;
/// impl World for Done {
///     fn observe(&mut self) -> Result<Vec<Option<PlanarPose>>, WorldError> {
///         Ok(vec![Some(PlanarPose::new(0.4, 0.0, 0.0))])
///     }
///     fn push(&mut self, _: &PlanStep) -> Result<PushFeedback, WorldError> {
///         Err(WorldError::Refused("not needed".into()))
///     }
/// }
/// let at = PlanarPose::new(0.4, 0.0, 0.0);
/// let task = Problem {
///     sizes: vec![BoxSize::new(0.08, 0.05)],
///     start: vec![at],
///     goal: vec![at],
///     table: Table { center_m: [0.4, 0.0], size_m: [0.6, 0.6] },
///     tolerance: Tolerance { position_m: 0.01, angle_rad: 0.087 },
///     pusher_radius_m: 0.015,
/// };
/// let report = Executor::builder(&task, &Anywhere).build().run(&mut Done, |p| {
///     eprintln!("{}", p.event);
/// });
/// assert!(report.success && report.pushes == 0);
/// ```
pub struct Executor<'a, R: Reach + ?Sized, M: ExecModel = LearnedViscous> {
    task: &'a Problem,
    cfg: ExecConfig,
    /// The reach, with the pushes the arm refused.
    banned: Banned<'a, R>,
    detect: Option<Box<Detect<'a>>>,
    /// The hinges known so far (given, or adopted from the detector).
    known: Vec<Hinge>,
    run: Run<M>,
    /// A box whose model could not be made (the run ends at its first step).
    model_error: Option<String>,
    refused: u32,
    idle_replans: u32,
    current: Option<Current>,
    /// After a "no plan" that a push toward the goal answered: push toward the goal, without
    /// planning, for as long as some push is predicted to get closer.
    greedy: bool,
    state: State,
    /// Events not yet handed out by [`Executor::step`].
    pending: VecDeque<Progress>,
}

impl<'a, R: Reach + ?Sized> Executor<'a, R, LearnedViscous> {
    /// A builder for the task `task` (its `start` is ignored) on an arm of reach `reach`, with
    /// no hinges, no detector, the default settings and [`LearnedViscous`] models.
    #[must_use]
    pub fn builder(task: &'a Problem, reach: &'a R) -> ExecutorBuilder<'a, R> {
        ExecutorBuilder {
            task,
            reach,
            hinges: Vec::new(),
            detect: None,
            cfg: ExecConfig::default(),
            model: PhantomData,
        }
    }
}

impl<R: Reach + ?Sized, M: ExecModel> Executor<'_, R, M> {
    /// The phase the next [`Self::step`] carries out (after the pending events).
    #[must_use]
    pub fn phase(&self) -> Phase {
        self.state.phase()
    }

    /// The hinges known so far.
    #[must_use]
    pub fn hinges(&self) -> &[Hinge] {
        &self.known
    }

    /// Each box's learned model as it stands, by box id (between two [`Self::step`]s: what
    /// the next plan is made with). Read-only: for tests and tools that check what a push
    /// taught (an outlier, [`Learning::Outlier`], must leave it as it was).
    #[must_use]
    pub fn models(&self) -> &[M] {
        &self.run.models
    }

    /// One step: the next pending event if there is one, else one phase against `world`.
    pub fn step<W: World + ?Sized>(&mut self, world: &mut W) -> Step {
        if let Some(p) = self.pending.pop_front() {
            return Step::Progress(p);
        }
        let state = std::mem::replace(&mut self.state, State::Plan);
        self.state = match state {
            State::Stopped(reason) => {
                self.state = State::Stopped(reason);
                return Step::Finished;
            }
            State::Observe => self.observe_first(world),
            State::Explore { k, crowded } => self.explore(world, k, crowded),
            State::Plan => self.plan(world),
            State::Push(round) => self.push(world, *round),
            State::Learn(pushed) => self.learn(world, *pushed),
            State::Replan { idle, event } => {
                self.run.replans += 1;
                if idle {
                    self.idle_replans += 1;
                }
                if let Some(e) = event {
                    self.emit(e);
                }
                State::Plan
            }
        };
        Step::Moved(self.state.phase())
    }

    /// Steps to the end, handing every event to `progress`; the report.
    pub fn run<W: World + ?Sized>(
        mut self,
        world: &mut W,
        mut progress: impl FnMut(&Progress),
    ) -> ExecReport {
        loop {
            match self.step(world) {
                Step::Progress(p) => progress(&p),
                Step::Moved(_) => {}
                Step::Finished => return self.finish(),
            }
        }
    }

    /// The record of the run. Before [`Phase::Stopped`] the run counts as stopped
    /// ([`StopReason::Stopped`]).
    #[must_use]
    pub fn finish(self) -> ExecReport {
        let reason = match self.state {
            State::Stopped(reason) => reason,
            _ => StopReason::Stopped {
                message: "the executor was finished before the end of its run".to_owned(),
            },
        };
        self.run.report(self.task, reason)
    }

    fn emit(&mut self, event: ExecEvent) {
        let p = self.run.progress(self.task, &self.cfg, event);
        self.pending.push_back(p);
    }

    /// [`Phase::Observe`]: the first observation, given to the detector.
    fn observe_first<W: World + ?Sized>(&mut self, world: &mut W) -> State {
        let (task, n) = (self.task, self.run.n);
        if let Some(message) = self.model_error.take() {
            return State::Stopped(StopReason::NoPlan { message });
        }
        if task.goal.len() != n {
            let message = format!("the task has {n} boxes but {} goals", task.goal.len());
            return State::Stopped(StopReason::NoPlan { message });
        }
        match observe_checked(world, n, self.cfg.tuning.observe_attempts) {
            Ok(o) => {
                self.run.first.clone_from(&o);
                self.run.obs = o;
            }
            Err(reason) => return State::Stopped(reason),
        }
        if self.detect.is_none() {
            return State::Plan;
        }
        self.detect_hinges();
        // Boxes with a neighbour close enough to be hinged to it, at the first observation.
        let fp = |c: &[PlanarPose], i: usize| Footprint::new(c[i], task.sizes[i]);
        let obs = &self.run.obs;
        let near = self.cfg.tuning.explore_neighbour_m;
        let crowded = (0..n)
            .filter(|&i| (0..n).any(|j| j != i && separation(&fp(obs, i), &fp(obs, j)) < near))
            .collect();
        State::Explore { k: 0, crowded }
    }

    /// Gives the current observation to the detector and adopts the new hinges it reports;
    /// those adopted (none without a detector).
    fn detect_hinges(&mut self) -> Vec<[usize; 2]> {
        let Some(d) = self.detect.as_mut() else {
            return Vec::new();
        };
        let reported = d(&self.run.obs);
        let (seen, params) = (self.run.seen(), self.run.params());
        self.cfg.tuning.adopt_hinges(
            &mut self.known,
            &reported,
            &self.run.obs,
            &seen,
            &params,
            self.task,
        )
    }

    /// Observes after a push of box `b` that the plan step `step` predicted, reads the headings
    /// in the axes the prediction expects (the pushed box and its `partner` where the step put
    /// them, the others where they were) and mends them on `hinges`. The history keeps the push.
    fn observe_after<W: World + ?Sized>(
        &mut self,
        world: &mut W,
        step: &PlanStep,
        partner: Option<usize>,
        hinges: &[Hinge],
    ) -> Result<Vec<PlanarPose>, StopReason> {
        let (sizes, b) = (&self.task.sizes, step.box_id);
        let after = observe_checked(world, self.run.n, self.cfg.tuning.observe_attempts)?;
        let mut expected = self.run.obs.clone();
        expected[b] = step.config[b];
        if let Some(o) = partner {
            expected[o] = step.config[o];
        }
        let mut after = self.cfg.tuning.disambiguate_axes(after, &expected, sizes);
        for boxes in self
            .cfg
            .tuning
            .mend_headings_on_hinges(&mut after, hinges, sizes)
        {
            self.emit(ExecEvent::HeadingsMended { boxes });
        }
        Ok(after)
    }

    /// [`Phase::Explore`]: exploratory push `k` before the first plan. While some box with a
    /// neighbour within [`ExecTuning::explore_neighbour_m`] at the first observation (`crowded`)
    /// has no known hinge, up to [`ExecTuning::explore_pushes`] pushes of the first such box,
    /// each toward its pose turned by [`ExecTuning::explore_turn_rad`]: one way, back, back
    /// again, and one way (a turning push shows a hinge: the partner follows at the anchor; the
    /// relative angle visits several distinct values, which a detector wants). The detector
    /// sees each result and a reported hinge is adopted at once. Not learned from: a hinged box
    /// does not move like a single box.
    fn explore<W: World + ?Sized>(
        &mut self,
        world: &mut W,
        k: usize,
        crowded: Vec<usize>,
    ) -> State {
        let (task, tuning) = (self.task, self.cfg.tuning);
        let open: Vec<usize> = crowded
            .iter()
            .copied()
            .filter(|i| !self.known.iter().any(|h| h.boxes.contains(i)))
            .collect();
        if k >= tuning.explore_pushes || open.is_empty() || self.run.pushes >= self.cfg.max_pushes {
            return State::Plan;
        }
        let next = State::Explore {
            k: k + 1,
            crowded: crowded.clone(),
        };
        let i = open[0];
        let turn = if matches!(k % 4, 0 | 3) {
            tuning.explore_turn_rad
        } else {
            -tuning.explore_turn_rad
        };
        let problem = Problem {
            start: self.run.obs.clone(),
            ..task.clone()
        };
        // Without the long push: an exploratory push turns the box a little, and the
        // detector's evidence (`explore_turn_rad`) was measured with these pushes.
        let rrt = RrtConfig {
            seed: self.cfg.rrt.seed,
            long_push_factor: 1.0,
            ..self.cfg.rrt
        };
        let Ok(frozen) = self.run.freeze(task, &rrt) else {
            return State::Plan;
        };
        let mut stats = crate::problem::PlanStats::default();
        let obs = &self.run.obs;
        let step = [turn, -turn].iter().find_map(|d| {
            let mut targets = obs.clone();
            targets[i].theta_rad += d;
            steer_hinged(
                &problem,
                &self.known,
                &frozen,
                &self.banned,
                obs,
                i,
                &targets,
                &rrt,
                &mut stats,
            )
        });
        let Some(step) = step else {
            return next;
        };
        match world.push(&step) {
            Ok(_) => {}
            Err(WorldError::Refused(_)) => return next,
            Err(e) => return State::Stopped(world_stop(e)),
        }
        self.run.pushes += 1;
        self.run.box_pushes[i] += 1;
        let known = self.known.clone();
        let after = match self.observe_after(world, &step, None, &known) {
            Ok(a) => a,
            Err(reason) => return State::Stopped(reason),
        };
        let before = std::mem::replace(&mut self.run.obs, after.clone());
        self.run.history.push(ExecutedPush {
            index: self.run.pushes,
            box_id: i,
            predicted: step.config[i],
            step,
            before,
            after,
            replanned: false,
        });
        let hinges_found = self.detect_hinges();
        self.emit(ExecEvent::Explored {
            push: self.run.pushes,
            box_id: i,
            neighbour_m: tuning.explore_neighbour_m,
            hinges_found,
        });
        next
    }

    /// Why the run is over before a planning round, if it is: every box at its goal, the push
    /// budget spent, or too many replans in a row.
    fn over(&self) -> Option<StopReason> {
        let task = self.task;
        if self
            .run
            .obs
            .iter()
            .zip(&task.goal)
            .zip(&task.sizes)
            .all(|((p, g), s)| task.tolerance.reached(p, g, *s))
        {
            return Some(StopReason::Success);
        }
        if self.run.pushes >= self.cfg.max_pushes {
            return Some(StopReason::PushBudget);
        }
        let idle = self.idle_replans;
        (idle >= self.cfg.tuning.max_idle_replans).then(|| StopReason::NoPlan {
            message: format!("{idle} replans in a row without a push that makes progress"),
        })
    }

    /// [`Phase::Plan`]: the round's problem (from the observation), frozen models and hinges,
    /// and the plan to follow: the current one, a push toward the goal, or a new plan.
    fn plan<W: World + ?Sized>(&mut self, world: &mut W) -> State {
        if let Some(reason) = self.over() {
            return State::Stopped(reason);
        }
        let problem = Problem {
            start: self.run.obs.clone(),
            ..self.task.clone()
        };
        let rrt = RrtConfig {
            seed: self.cfg.rrt.seed.wrapping_add(u64::from(self.run.replans)),
            ..self.cfg.rrt
        };
        let frozen = match self.run.freeze(self.task, &rrt) {
            Ok(f) => f,
            Err(e) => {
                return State::Stopped(StopReason::NoPlan {
                    message: format!("a learned model is unusable: {e}"),
                });
            }
        };
        let live = self.refresh_hinges();
        match self.pick_plan(world, &problem, &live, &frozen, &rrt) {
            Ok((plan, k, fresh)) => State::Push(Box::new(Round {
                problem,
                rrt,
                frozen,
                live,
                plan,
                k,
                fresh,
            })),
            Err(reason) => State::Stopped(reason),
        }
    }

    /// The known hinges checked against the observation and refreshed; those to plan with, with
    /// their current parameters (the pair filter's once it has learned, else the members'
    /// models'). A hinge the observation contradicts (its anchor's images in the two boxes
    /// apart by more than the planner accepts at a start) was a wrong detection or a wrong
    /// anchor: it is dropped with its pair filter, so the run plans without it instead of
    /// ending on an invalid start. The detector may report it again; it is then adopted afresh
    /// at the observation of that time. (First the members' headings are read to fit their
    /// hinge where a reading does.)
    fn refresh_hinges(&mut self) -> Vec<Hinge> {
        let (task, tuning) = (self.task, self.cfg.tuning);
        let _ = tuning.mend_headings_on_hinges(&mut self.run.obs, &self.known, &task.sizes);
        let before = self.known.len();
        let mut kept = Vec::with_capacity(before);
        for h in std::mem::take(&mut self.known) {
            let [a, c] = h.boxes;
            // Out-of-range boxes stay for the planner to refuse with its message.
            let (Some(&pa), Some(&pc)) = (self.run.obs.get(a), self.run.obs.get(c)) else {
                kept.push(h);
                continue;
            };
            let gap = h.pair.anchor_gap_m(&[pa, pc]);
            if gap > START_ANCHOR_TOLERANCE_M || !gap.is_finite() {
                self.run.pairs.retain(|(k, _)| *k != h.boxes);
                self.emit(ExecEvent::HingeDropped {
                    boxes: h.boxes,
                    gap_m: gap,
                });
            } else {
                kept.push(h);
            }
        }
        self.known = kept;
        if self.known.len() != before {
            self.current = None;
        }
        if self.detect.is_some() {
            let seen = self.run.seen();
            tuning.grow_seen_bends(&mut self.known, &self.run.obs, &seen, task);
        }
        let mut live: Vec<Hinge> = self.known.clone();
        for h in &mut live {
            if let Some((_, f)) = self.run.pairs.iter().find(|(k, _)| *k == h.boxes)
                && let Ok(pair) = h.pair.with_params(f.model().params)
            {
                h.pair = pair;
                continue;
            }
            let [a, c] = h.boxes;
            if let (Some(ma), Some(mc)) = (self.run.models.get(a), self.run.models.get(c))
                && let Ok(pair) = h.pair.with_params([ma.viscous(), mc.viscous()])
            {
                h.pair = pair;
            }
        }
        live
    }

    /// The plan to follow this round: the current one; after a "no plan", one push toward the
    /// goal while one is predicted to get closer; else a new plan ([`Self::plan_anew`]).
    fn pick_plan<W: World + ?Sized>(
        &mut self,
        world: &mut W,
        problem: &Problem,
        live: &[Hinge],
        frozen: &[PlanningModel],
        rrt: &RrtConfig,
    ) -> Result<Current, StopReason> {
        let mut toward = None;
        if self.current.is_none() && self.greedy && self.cfg.toward_goal_without_plan {
            // After a "no plan" with the tipping guard and without it: every face may be pushed,
            // as by the first push toward the goal.
            let unguarded = RrtConfig {
                min_push_depth_m: 0.0,
                ..*rrt
            };
            toward = toward_goal(problem, live, frozen, &self.banned, &unguarded);
            self.greedy = toward.is_some();
        }
        match (self.current.take(), toward) {
            (Some(c), _) => Ok(c),
            (None, Some(step)) => {
                self.emit(ExecEvent::TowardGoal {
                    box_id: step.box_id,
                });
                Ok((one_push_plan(&self.run.obs, step), 0, true))
            }
            (None, None) => self.plan_anew(world, problem, live, frozen, rrt),
        }
    }

    /// A new plan ([`PlanTuning::plan_retrying`]); when there is none, one push toward the goal
    /// ([`ExecConfig::toward_goal_without_plan`]) or the end of the run. A plan of more than
    /// half the pushes left (it will not survive the misses and replans), or without hinges of
    /// more than [`PlanTuning::prefer_pushes_per_box`] per box away from its goal, makes the
    /// planner look for a shorter one.
    fn plan_anew<W: World + ?Sized>(
        &mut self,
        world: &mut W,
        problem: &Problem,
        live: &[Hinge],
        frozen: &[PlanningModel],
        rrt: &RrtConfig,
    ) -> Result<Current, StopReason> {
        let away = (0..problem.sizes.len())
            .filter(|&i| {
                !problem
                    .tolerance
                    .reached(&problem.start[i], &problem.goal[i], problem.sizes[i])
            })
            .count();
        let half_left = (self.cfg.max_pushes.saturating_sub(self.run.pushes) / 2) as usize;
        let prefer = if live.is_empty() {
            half_left.min(self.cfg.tuning.plan.prefer_pushes_per_box * away.max(1))
        } else {
            half_left
        };
        let mut planned = self.cfg.tuning.plan.plan_retrying(
            problem,
            live,
            frozen,
            &self.banned,
            rrt,
            prefer,
            &|| world.stop_requested(),
        );
        // A plan that pushes shallow faces (a box may tip) is better than none.
        let unguarded = RrtConfig {
            min_push_depth_m: 0.0,
            ..*rrt
        };
        let guarded = problem.sizes.iter().any(|s| {
            crate::push::Edge::ALL
                .iter()
                .any(|e| crate::rrt::shallow_face(*e, *s, rrt.min_push_depth_m))
        });
        let rrt = if guarded && matches!(planned, Err(PlanError::NoPlan { .. })) {
            planned = self.cfg.tuning.plan.plan_retrying(
                problem,
                live,
                frozen,
                &self.banned,
                &unguarded,
                prefer,
                &|| world.stop_requested(),
            );
            &unguarded
        } else {
            rrt
        };
        let fallback = match &planned {
            Err(PlanError::NoPlan { .. }) if self.cfg.toward_goal_without_plan => {
                toward_goal(problem, live, frozen, &self.banned, rrt)
            }
            _ => None,
        };
        match (planned, fallback) {
            (Ok(p), _) => {
                self.run.plans.push(p.clone());
                self.emit(ExecEvent::Planned {
                    pushes: p.steps.len(),
                });
                Ok((p, 0, true))
            }
            (Err(error), Some(step)) => {
                self.run.replans += 1;
                self.greedy = true;
                let box_id = step.box_id;
                self.emit(ExecEvent::NoPlanTowardGoal { error, box_id });
                Ok((one_push_plan(&self.run.obs, step), 0, true))
            }
            (Err(e @ PlanError::Stopped { .. }), None) => Err(StopReason::Stopped {
                message: format!("while planning: {e}"),
            }),
            (Err(e), None) => {
                self.run.failed_planning = Some(Box::new(PlanningCase {
                    problem: problem.clone(),
                    hinges: live.to_vec(),
                    models: frozen.to_vec(),
                    refused_paths_m: self.banned.paths.clone(),
                    rrt: *rrt,
                    prefer_steps: prefer,
                }));
                Err(StopReason::NoPlan {
                    message: e.to_string(),
                })
            }
        }
    }

    /// [`Phase::Push`]: the push toward the plan's next configuration, executed. The boxes
    /// away from their pose in that configuration, farthest first (metric of the planner); the
    /// farthest one some push brings closer is pushed. Every box is tried before a replan: of a
    /// hinged pair the partner is often the box the plan's step moves most, and only a push of
    /// the member the plan pushes brings it there.
    fn push<W: World + ?Sized>(&mut self, world: &mut W, round: Round) -> State {
        let Some(next) = round.plan.steps.get(round.k) else {
            // Used up short of the task's tolerance: plan again from here.
            return State::Replan {
                idle: true,
                event: None,
            };
        };
        let target = next.config.clone();
        let away = farthest_first(
            &self.run.obs,
            &target,
            &self.task.sizes,
            round.rrt.angle_weight_m_per_rad,
            |_, d| d >= self.cfg.tuning.step_reached_m,
        );
        if away.is_empty() {
            // Already there: the plan's step is done.
            self.current = Some((round.plan, round.k + 1, round.fresh));
            return State::Plan;
        }
        let mut stats = crate::problem::PlanStats::default();
        let obs = &self.run.obs;
        let here = round.fresh && round.plan.start == *obs;
        // A push toward the goal was chosen from these very poses for the goal: it is made as
        // it is (steered again toward its predicted end, another box's push may come closer to
        // that end and no closer to the goal).
        let step = if self.greedy && here && round.k == 0 {
            Some(next.clone())
        } else {
            away.iter()
                .find_map(|&i| {
                    steer_hinged(
                        &round.problem,
                        &round.live,
                        &round.frozen,
                        &self.banned,
                        obs,
                        i,
                        &target,
                        &round.rrt,
                        &mut stats,
                    )
                })
                .or_else(|| here.then(|| next.clone()))
        };
        let Some(step) = step else {
            return State::Replan {
                idle: true,
                event: Some(ExecEvent::NoCloserPush { box_id: away[0] }),
            };
        };
        let b = step.box_id;
        match world.push(&step) {
            Ok(feedback) => {
                self.run.pushes += 1;
                self.run.box_pushes[b] += 1;
                self.idle_replans = 0;
                State::Learn(Box::new(Pushed {
                    round,
                    step,
                    target,
                    feedback,
                }))
            }
            Err(WorldError::Refused(m)) => {
                self.refused += 1;
                if self.refused > self.cfg.max_refused {
                    let refused = self.refused;
                    return State::Stopped(StopReason::NoPlan {
                        message: format!("the arm refused {refused} pushes; the last: {m}"),
                    });
                }
                if let (Some(a), Some(z)) = (step.pusher_path_m.first(), step.pusher_path_m.last())
                {
                    self.banned.paths.push((*a, *z));
                }
                State::Replan {
                    idle: false,
                    event: Some(ExecEvent::Refused {
                        box_id: b,
                        reason: m,
                    }),
                }
            }
            Err(e) => State::Stopped(world_stop(e)),
        }
    }

    /// [`Phase::Learn`]: observes the push's outcome, learns from it, keeps the plan when the
    /// observation is close to it, and gives the observation to the detector.
    fn learn<W: World + ?Sized>(&mut self, world: &mut W, pushed: Pushed) -> State {
        let Pushed {
            round,
            step,
            target,
            feedback,
        } = pushed;
        let (task, tuning) = (self.task, self.cfg.tuning);
        let b = step.box_id;
        // What the robot expects: box b where its push was predicted to end, its partner too.
        let partner = round
            .live
            .iter()
            .find(|h| h.boxes.contains(&b))
            .map(|h| h.boxes[usize::from(h.boxes[0] == b)]);
        let after = match self.observe_after(world, &step, partner, &round.live) {
            Ok(a) => a,
            Err(reason) => return State::Stopped(reason),
        };
        let before = self.run.obs.clone();
        let force = feedback.mean_force_n.filter(|f| f.is_finite() && *f > 0.0);
        // A push whose outcome is far outside anything a push does (the pusher slid off a
        // corner, the box hit another) would corrupt the estimate: not learned from.
        let predicted = step.config[b];
        let (e_pred, a_pred) = pose_error(&after[b], &predicted, task.sizes[b]);
        let travel = step.push.pusher_travel_m();
        let outlier = e_pred
            > tuning.outlier_travel_fraction * travel.max(tuning.outlier_min_travel_m)
            || a_pred > tuning.outlier_angle_rad;
        let learned = if outlier {
            // Not learned from, so the same push would be planned again from the same place.
            if let (Some(a), Some(z)) = (step.pusher_path_m.first(), step.pusher_path_m.last()) {
                self.banned.outlier((*a, *z));
            }
            Err(PlannerError::IllConditioned {
                what: "the box did not move like a push (contact lost?)",
            })
        } else {
            self.learn_from(&round.live, &step, [&before, &after], force)
        };
        if let Ok(Some(rep)) = &learned {
            let est = self.run.models[b].estimate();
            let record = PushRecord::new(self.run.records[b].len() + 1, rep, &est);
            self.run.records[b].push(record);
        }
        let on_plan = tuning.close(task, &self.cfg, &round.live, &after, &target);
        self.current = on_plan.then_some((round.plan, round.k + 1, false));
        if !on_plan {
            self.run.replans += 1;
        }
        self.run.history.push(ExecutedPush {
            index: self.run.pushes,
            box_id: b,
            step,
            before,
            after: after.clone(),
            predicted,
            replanned: !on_plan,
        });
        self.run.obs = after;
        let hinges_found = self.detect_hinges();
        if !hinges_found.is_empty() && self.current.take().is_some() {
            self.run.replans += 1;
        }
        let learning = match (&learned, partner) {
            _ if outlier => Learning::Outlier,
            (Err(_), _) => Learning::NotLearned,
            (Ok(None), Some(o)) => self.pair_learning(b, o),
            _ => Learning::Learned,
        };
        self.emit(ExecEvent::Pushed {
            push: self.run.pushes,
            box_id: b,
            error_m: e_pred,
            error_rad: a_pred,
            learning,
            off_plan: !on_plan,
            hinges_found,
        });
        State::Plan
    }

    /// Learns from the push `step` of box `b` observed from `before` to `after`: the pair's
    /// filter when `b` is a member of one of `live` (`Ok(None)`), else the box's own model (its
    /// step report; an update the force makes fail is done again without it).
    fn learn_from(
        &mut self,
        live: &[Hinge],
        step: &PlanStep,
        [before, after]: [&[PlanarPose]; 2],
        force: Option<f64>,
    ) -> Result<Option<StepReport>, PlannerError> {
        let b = step.box_id;
        if let Some(h) = live.iter().find(|h| h.boxes.contains(&b)) {
            let tuning = &self.cfg.tuning;
            return learn_pair(
                &mut self.run.pairs,
                h,
                b,
                [before, after],
                &step.push,
                force,
                tuning,
            )
            .map(|()| None);
        }
        let model = &mut self.run.models[b];
        let observed = |mean_force_n| Observation {
            pose: after[b],
            mean_force_n,
        };
        model
            .learn_executed(&step.push, &step.pusher_path_m, &observed(force))
            .or_else(|_| model.learn_executed(&step.push, &step.pusher_path_m, &observed(None)))
            .map(Some)
    }

    /// What the pair filter of the pushed box `b` (partner `o`) has learned, for the event.
    fn pair_learning(&self, b: usize, o: usize) -> Learning {
        self.run
            .pairs
            .iter()
            .find(|(k, _)| k.contains(&b))
            .map_or(Learning::Learned, |(k, f)| {
                let e = f.estimate();
                Learning::Pair {
                    partner: o,
                    boxes: *k,
                    c_m: e.c_m,
                    partner_load_ratio: if k[0] == b {
                        e.alpha1_ratio
                    } else {
                        e.alpha1_ratio.recip()
                    },
                }
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::viscous::Viscous;

    fn pair(sizes: [BoxSize; 2]) -> Hinge {
        let v = Viscous::new(200.0, 200.0 * 0.02 * 0.02).expect("viscous");
        let anchor = [[0.038, 0.0], [-0.038, 0.0]];
        Hinge {
            boxes: [0, 1],
            pair: HingedPair::new(sizes, anchor, [v, v]).expect("pair"),
        }
    }

    /// A task on a table centred at `center_m` of `size_m`, the task's usual tolerance (1 cm,
    /// 5 degrees) and pusher (15 mm).
    fn task_on(
        center_m: [f64; 2],
        size_m: [f64; 2],
        sizes: Vec<BoxSize>,
        start: Vec<PlanarPose>,
        goal: Vec<PlanarPose>,
    ) -> Problem {
        Problem {
            sizes,
            start,
            goal,
            table: crate::problem::Table { center_m, size_m },
            tolerance: crate::problem::Tolerance {
                position_m: 0.01,
                angle_rad: 0.087,
            },
            pusher_radius_m: 0.015,
        }
    }

    #[test]
    fn a_hinged_member_follows_its_plan_within_wider_thresholds() {
        let s = BoxSize::new(0.08, 0.05);
        let at = |x: f64| PlanarPose::new(x, 0.1, 0.0);
        let here = vec![at(0.3), at(0.385), at(0.6)];
        let task = task_on([0.5, 0.0], [0.8, 0.8], vec![s; 3], here.clone(), here);
        let cfg = ExecConfig::default();
        let hinges = [pair([s, s])];
        let plan = task.start.clone();
        // 2 cm off: a hinged member stays on the plan, a free box does not; without the hinge
        // neither does.
        let mut member_off = plan.clone();
        member_off[1].x_m += 0.02;
        let mut free_off = plan.clone();
        free_off[2].x_m += 0.02;
        assert!(cfg.tuning.close(&task, &cfg, &hinges, &member_off, &plan));
        assert!(!cfg.tuning.close(&task, &cfg, &[], &member_off, &plan));
        assert!(!cfg.tuning.close(&task, &cfg, &hinges, &free_off, &plan));
        // ... and the angle alike (0.2 rad against 0.1 and 0.25).
        let mut turned = plan.clone();
        turned[0].theta_rad += 0.2;
        assert!(cfg.tuning.close(&task, &cfg, &hinges, &turned, &plan));
        assert!(!cfg.tuning.close(&task, &cfg, &[], &turned, &plan));
        // Beyond the wider thresholds a member replans too.
        member_off[1].x_m += 0.01;
        assert!(!cfg.tuning.close(&task, &cfg, &hinges, &member_off, &plan));
    }

    #[test]
    fn hinged_plans_restart_with_doubling_budgets_up_to_their_own_total() {
        assert_eq!(
            PlanTuning::default().budgets(false, 20_000),
            vec![20_000; 3]
        );
        let b = PlanTuning::default().budgets(true, 20_000);
        assert_eq!(
            b,
            vec![
                500, 1000, 2000, 4000, 8000, 16_000, 20_000, 20_000, 20_000, 8500
            ],
            "{b:?}"
        );
        assert_eq!(b.iter().sum::<u64>(), 100_000);
        // A budget below the first restart's: its own attempts.
        assert_eq!(PlanTuning::default().budgets(true, 100), vec![100; 5]);
        assert_eq!(PlanTuning::default().budgets(true, 1), vec![1; 5]);
        assert!(PlanTuning::default().budgets(true, 0).is_empty());
        assert!(
            PlanTuning::default()
                .budgets(false, 0)
                .iter()
                .all(|&b| b == 0)
        );
    }

    #[test]
    fn a_flipped_heading_is_read_again_to_fit_the_hinge() {
        let s = BoxSize::new(0.08, 0.05);
        let h = pair([s, s]);
        let truth = [
            PlanarPose::new(0.40, 0.10, 0.3),
            h.pair.other_pose(0, &PlanarPose::new(0.40, 0.10, 0.3), 0.4),
        ];
        assert!(h.pair.anchor_gap_m(&truth) < 1e-9);
        // Box 1 read half a turn off (its footprint is the same): the anchor image is 76 mm off.
        let mut seen = vec![truth[0], truth[1]];
        seen[1].theta_rad += std::f64::consts::PI;
        assert!(h.pair.anchor_gap_m(&[seen[0], seen[1]]) > 0.07);
        let mended = ExecTuning::default().mend_headings_on_hinges(
            &mut seen,
            std::slice::from_ref(&h),
            &[s, s],
        );
        assert_eq!(mended, vec![[0, 1]]);
        assert!(h.pair.anchor_gap_m(&[seen[0], seen[1]]) < 1e-9);
        for (q, t) in seen.iter().zip(&truth) {
            assert!(
                slp_hal::math::angle_error(q.theta_rad, t.theta_rad, std::f64::consts::TAU) < 1e-9,
                "{q:?} {t:?}"
            );
            assert_eq!((q.x_m, q.y_m), (t.x_m, t.y_m));
        }
        // A consistent reading is left alone.
        let mut same = truth.to_vec();
        assert!(
            ExecTuning::default()
                .mend_headings_on_hinges(&mut same, std::slice::from_ref(&h), &[s, s])
                .is_empty()
        );
        assert_eq!(same, truth.to_vec());
        // A member 5 cm away fits no reading: nothing is changed, the caller drops the hinge.
        let mut far = truth.to_vec();
        far[1].x_m += 0.05;
        let before = far.clone();
        assert!(
            ExecTuning::default()
                .mend_headings_on_hinges(&mut far, std::slice::from_ref(&h), &[s, s])
                .is_empty()
        );
        assert_eq!(far, before);
    }

    #[test]
    fn a_detected_hinges_limits_grow_to_the_bends_seen_and_stop_short_of_contact() {
        let s = BoxSize::new(0.08, 0.05);
        let v = Viscous::new(200.0, 200.0 * 0.02 * 0.02).expect("viscous");
        // Faces 20 mm apart at the anchor.
        let pair = HingedPair::new([s, s], [[0.05, 0.0], [-0.05, 0.0]], [v, v]).expect("pair");
        let range = |margin: f64| match pair.bend_range(0.0, margin) {
            Ok(BendRange::Limited { lo_rad, hi_rad }) => [lo_rad, hi_rad],
            other => panic!("a pair whose boxes touch somewhere has limits: {other:?}"),
        };
        let (touch, limit) = (
            range(0.0),
            range(ExecTuning::default().detected_bend_margin_m),
        );
        assert!(touch[1] > limit[1] + 0.02, "{touch:?} {limit:?}");
        let at = |bend: f64| {
            let p0 = PlanarPose::new(0.4, 0.0, 0.1);
            vec![p0, pair.other_pose(0, &p0, bend)]
        };
        let task = task_on([0.45, 0.0], [0.5, 0.7], vec![s; 2], at(0.0), at(-0.1));
        let mut run = Run::<LearnedViscous> {
            n: 2,
            models: Vec::new(),
            records: vec![Vec::new(); 2],
            box_pushes: vec![0; 2],
            pushes: 0,
            replans: 0,
            first: at(0.0),
            obs: at(0.0),
            plans: Vec::new(),
            history: Vec::new(),
            pairs: Vec::new(),
            failed_planning: None,
        };
        let close = |h: &Hinge, want: [f64; 2]| {
            let got = h.pair.bend_limits_rad.expect("limits");
            assert!(
                (got[0] - want[0]).abs() < 1e-9 && (got[1] - want[1]).abs() < 1e-9,
                "{got:?} against {want:?}"
            );
        };
        let anchor = pair.anchor_world(0, &run.obs[0]);
        let h = hinge_at(&run.obs, &run.seen(), [0, 1], anchor, &task, [v, v]).expect("hinge");
        // Adopted straight: the seen bend and the goal's.
        close(&h, [-0.1, 0.0]);
        // The pair is then seen bent: the limits take the bend in.
        let bent = 0.5 * limit[1];
        run.obs = at(bent);
        let mut known = vec![h];
        ExecTuning::default().grow_seen_bends(&mut known, &run.obs, &run.seen(), &task);
        close(&known[0], [-0.1, bent]);
        // An observation at which the modelled footprints overlap (a camera's short footprints,
        // a detector's anchor a few millimetres off) changes nothing.
        run.obs = at(touch[0] - 0.02);
        let mut far = known.clone();
        ExecTuning::default().grow_seen_bends(&mut far, &run.obs, &run.seen(), &task);
        assert_eq!(far[0].pair.bend_limits_rad, known[0].pair.bend_limits_rad);
        // Seen bends closer than the collision margin are cut at the margin.
        run.first = at(0.5 * (limit[1] + touch[1]));
        run.obs = at(0.1);
        ExecTuning::default().grow_seen_bends(&mut far, &run.obs, &run.seen(), &task);
        close(&far[0], [-0.1, limit[1]]);
    }

    #[test]
    fn a_square_member_is_tried_at_every_quarter_turn() {
        let r = BoxSize::new(0.08, 0.05);
        let q = BoxSize::new(0.076, 0.076);
        let h = pair([r, q]);
        let p0 = PlanarPose::new(0.45, -0.05, -0.2);
        let truth = [p0, h.pair.other_pose(0, &p0, -0.3)];
        let mut seen = truth.to_vec();
        seen[1].theta_rad -= std::f64::consts::FRAC_PI_2;
        assert!(h.pair.anchor_gap_m(&[seen[0], seen[1]]) > 0.03);
        let mended = ExecTuning::default().mend_headings_on_hinges(
            &mut seen,
            std::slice::from_ref(&h),
            &[r, q],
        );
        assert_eq!(mended, vec![[0, 1]]);
        assert!(h.pair.anchor_gap_m(&[seen[0], seen[1]]) < 1e-9);
    }
}
