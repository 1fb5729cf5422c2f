//! The execution loop of paper section IV-C as a state machine over a [`World`]: observe, plan,
//! push the box farthest from its next planned pose (the push computed from its OBSERVED pose),
//! observe, learn, replan when the world drifts from the plan.
//!
//! The loop, one push per iteration:
//! 1. [`World::observe`] (the arm out of the camera's view). Every box within
//!    [`Problem::tolerance`] of its goal: [`StopReason::Success`].
//! 2. Without a current plan, plan from the observed configuration ([`plan_retrying`]) with
//!    each box's current learned model ([`PlanningModel::snapshot`] of a [`LearnedViscous`]).
//!    No plan found: one push toward the goal itself ([`ExecConfig::toward_goal_without_plan`])
//!    is the plan, and so on while such a push is predicted to get closer; then plan again, and
//!    a second "no plan" with no such push ends the run.
//! 3. The box farthest from its pose in the plan's next configuration that some push brings
//!    closer is pushed toward that pose by [`crate::rrt::steer_hinged`] from its observed pose;
//!    [`World::push`] executes it.
//! 4. Observe; that box's model learns from the push ([`learn_step`]; a member of a hinged pair:
//!    the pair's filter, [`PairEkf`], from both members).
//! 5. Observed configuration within [`ExecConfig::replan_position_m`] and
//!    [`ExecConfig::replan_angle_rad`] of the plan's next configuration: the plan advances;
//!    else it is dropped and step 2 replans.
//!
//! A push the arm refuses ([`WorldError::Refused`]) is banned (its pusher path counts as
//! unreachable from then on) and the loop replans, up to [`ExecConfig::max_refused`] times. The
//! loop never panics on what a world returns: a missing box, a non-finite pose or a malformed
//! observation is a [`StopReason`].

use serde::{Deserialize, Serialize};
use slp_hal::PlanarPose;

use crate::geometry::{Footprint, separation};
use crate::hinged::{BendRange, HingedPair, PairEkf, PairObservation, PairPush};
use crate::learner::{Noise, Observation};
use crate::model::{EstimatorKind, LearnedViscous, PushRecord, learn_step};
use crate::problem::{Hinge, Plan, PlanStep, Problem, Reach, pose_error};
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
        }
    }
}

/// A push whose observed end is farther from its prediction than this fraction of the pusher's
/// travel is an outlier (not learned from).
pub const OUTLIER_TRAVEL_FRACTION: f64 = 0.6;
/// ... or whose heading is this far off, rad.
pub const OUTLIER_ANGLE_RAD: f64 = 0.5;
/// Prior standard deviation of the log friction load of each box of a hinged pair's filter
/// ([`PairEkf::with_c_prior`], started from the boxes' own models when the pair is first
/// pushed): the loads are guesses from one mass for all, and their ratio, which decides how the
/// pair bends, is not known at all.
pub const PAIR_LOAD_LOG_STD: f64 = 1.0;
/// ... and of each box's log `c` (a footprint's guess, or what the box learned alone).
pub const PAIR_C_LOG_STD: f64 = 0.25;

/// Seeds tried before a replan counts as failed (each with the whole iteration budget) when no
/// hinge is known.
pub const PLAN_ATTEMPTS: u64 = 3;

/// With hinges, the iteration budget of one plan in multiples of the configured one, spent in
/// restarts ([`plan_budgets`]). At 3 (the free boxes' total), the "no plan" cases of the hinged
/// runs `gen-8-4` and `gen-8-13` (`slp gen --seed 8`) planned with one of the next two seeds
/// (`slp bench plan --case`): the restarts' luck, not the problem. At 5 both plan on their own
/// seed, in the iterations the longer budget adds (8957 and 9728 nodes).
pub const HINGED_PLAN_ATTEMPTS: u64 = 5;

/// How much farther than [`ExecConfig::replan_position_m`] and [`ExecConfig::replan_angle_rad`]
/// a member of a hinged pair may be from the plan before the executor replans. The pair model
/// predicts the partner a push drags to 5 mm and 5-12 degrees, so at the single-box thresholds
/// nearly every pair push replanned (30 of 40 pushes), and a run that follows only the first
/// step of each new random tree wanders. The plan's configurations stay waypoints: every push is
/// computed (and checked for collisions and reach) from the observed poses.
pub const HINGED_REPLAN_FACTOR: f64 = 2.5;

/// The first restart's iteration budget of a plan with hinges; each next one doubles, up to the
/// configured budget. Over 30 seeds of the hinged-pair planning test 29 found a plan within 29 to
/// 147 iterations and the 30th none within 20 000 (`tests/rrt_hinged.rs`): a tree that has not
/// found the goal early seldom does later, so short restarts beat one long search.
pub const HINGED_FIRST_BUDGET: u64 = 500;

/// The iteration budgets of the attempts of one plan, in order, for a configured budget of
/// `max_iterations`: [`PLAN_ATTEMPTS`] times `max_iterations` without hinges; with hinges
/// doubling restarts from [`HINGED_FIRST_BUDGET`] (capped at `max_iterations`) whose sum is
/// `HINGED_PLAN_ATTEMPTS * max_iterations` ([`HINGED_PLAN_ATTEMPTS`]).
#[must_use]
pub fn plan_budgets(hinged: bool, max_iterations: u64) -> Vec<u64> {
    if !hinged {
        return vec![max_iterations; PLAN_ATTEMPTS as usize];
    }
    let total = HINGED_PLAN_ATTEMPTS.saturating_mul(max_iterations);
    let mut budgets = Vec::new();
    let mut spent = 0u64;
    let mut next = HINGED_FIRST_BUDGET.min(max_iterations).max(1);
    while spent < total {
        let b = next.min(total - spent);
        budgets.push(b);
        spent += b;
        next = next.saturating_mul(2).min(max_iterations.max(1));
    }
    budgets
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
    before: &[PlanarPose],
    after: &[PlanarPose],
    push: &crate::push::Push,
    force_n: Option<f64>,
) -> Result<(), crate::error::PlannerError> {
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
                PAIR_LOAD_LOG_STD,
                PAIR_C_LOG_STD,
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

/// A hinged plan longer than the caller's `prefer_steps` is followed by up to this many more
/// attempts (fresh seeds, each with the budget that found it), and the shortest plan is kept:
/// the random tree's plans for a pair vary by half between seeds (`slp bench plan` on the
/// generated pairs: 24 to 37 pushes for one problem), and a pair's run spends its push budget.
pub const SHORTER_PLAN_ATTEMPTS: u64 = 3;

/// The shorter-plan attempts after a plan found at restart `k` take the seeds
/// `SHORTER_PLAN_SEED_BASE + 3 k + j` of [`plan_retrying`]'s stream (restart `k` takes `k`).
/// 8 was the number of restarts before [`HINGED_PLAN_ATTEMPTS`] went from 3 to 5; it is kept so
/// that the longer budget changes only the runs whose restarts all failed (with the new count,
/// every run with a long hinged plan had drawn other shorter plans, and the survey could not
/// tell the budget's effect from that reshuffle).
pub const SHORTER_PLAN_SEED_BASE: u64 = 8;

/// [`crate::rrt::plan_hinged_until`] with one seed per budget of [`plan_budgets`] (a random
/// tree that failed within its budget often succeeds with another seed); the last error when
/// none does. Hinged pairs plan toward their goals moved onto the hinges' models
/// ([`planning_goal`]), and a hinged plan of more than `prefer_steps` pushes is compared with
/// [`SHORTER_PLAN_ATTEMPTS`] more (the shortest is returned; ties keep the first).
pub fn plan_retrying(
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
    let budgets = plan_budgets(!hinges.is_empty(), rrt.max_iterations);
    let mut last = None;
    for (k, &budget) in (0u64..).zip(&budgets) {
        let cfg = RrtConfig {
            seed: seed(k),
            max_iterations: budget,
            ..*rrt
        };
        match plan_hinged_until(problem, hinges, models, reach, &cfg, stop) {
            Ok(p) if hinges.is_empty() || p.steps.len() <= prefer_steps => return Ok(p),
            Ok(mut best) => {
                // Further seeds after the restarts' (none repeats one tried: the restarts after
                // `k` are not run).
                let more = SHORTER_PLAN_SEED_BASE;
                for j in 0..SHORTER_PLAN_ATTEMPTS {
                    let cfg = RrtConfig {
                        seed: seed(more + k * SHORTER_PLAN_ATTEMPTS + j),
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
    /// Pushes the arm refused, pusher path start and end (refused again within 5 mm of both).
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

/// Progress after each push or replan, for a UI or a log.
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
    pub message: String,
}

/// A reach that also refuses the pushes the arm has refused (same start and end within 5 mm).
struct Banned<'a, R: Reach + ?Sized> {
    inner: &'a R,
    paths: Vec<([f64; 2], [f64; 2])>,
}

impl<R: Reach + ?Sized> Reach for Banned<'_, R> {
    fn reachable(&self, path_m: &[[f64; 2]]) -> bool {
        let near = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).hypot(a[1] - b[1]) < 0.005;
        let (Some(first), Some(last)) = (path_m.first(), path_m.last()) else {
            return false;
        };
        self.inner.reachable(path_m)
            && !self
                .paths
                .iter()
                .any(|(a, b)| near(*a, *first) && near(*b, *last))
    }
}

/// Looks this many times before a missing box (or an observation the world could not make,
/// [`WorldError::Refused`]) ends the run: a dropped frame or a hand passing over the table is
/// transient, a box that fell off the table is not.
pub const OBSERVE_ATTEMPTS: u32 = 3;

/// Observes and checks the answer, looking again (up to [`OBSERVE_ATTEMPTS`] looks) while a box
/// is missing or the world could not observe.
fn observe_checked<W: World + ?Sized>(
    world: &mut W,
    n: usize,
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
        if attempt >= OBSERVE_ATTEMPTS {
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

/// A box whose sides differ by less than this fraction of the longer one may be seen with its
/// axes swapped: a camera measures its sides to a few millimetres, so "length" and "breadth"
/// can trade places between two frames, and its heading jumps by a quarter turn.
pub const AMBIGUOUS_SIDES_FRACTION: f64 = 0.15;

/// Reads each box's observed heading in the axes closest to the expected one: adds the
/// multiple of the camera's ambiguity (a half turn for a rectangle, whose image is the same
/// turned by pi; a quarter turn for a near-square box, whose "length" and "breadth" a camera
/// measuring sides to a few millimetres may swap between frames) that brings it nearest to the
/// expected heading. The expected one carries the predicted rotation of the push, so only the
/// prediction's error must stay below half the ambiguity; the sizes the robot keeps for the box
/// stay the ones it measured first.
#[must_use]
pub fn disambiguate_axes(
    mut seen: Vec<PlanarPose>,
    expected: &[PlanarPose],
    sizes: &[crate::push::BoxSize],
) -> Vec<PlanarPose> {
    for ((p, e), s) in seen.iter_mut().zip(expected).zip(sizes) {
        let step = heading_step(s);
        let k = ((e.theta_rad - p.theta_rad) / step).round();
        if k.is_finite() {
            p.theta_rad += k * step;
        }
    }
    seen
}

/// Picks, for the members of each hinge in `hinges` whose anchor images `seen` puts more than
/// [`START_ANCHOR_TOLERANCE_M`] apart, the readings of their headings (a rectangle's up to a
/// half turn, a square's up to a quarter turn, as [`disambiguate_axes`]) that bring the images
/// within it, the closest such pair of readings. The camera cannot tell those readings apart,
/// and a reading picked by the prediction alone flips a member whose turn was mispredicted by
/// over a quarter turn: its anchor image then lands on the far end of the box (`gen-8-18`,
/// 68 mm), and learning from it drives the pair's load ratio to nothing. Returns the hinges
/// mended. Hinges that no reading mends are left for the caller.
fn mend_headings_on_hinges(
    seen: &mut [PlanarPose],
    hinges: &[Hinge],
    sizes: &[crate::push::BoxSize],
) -> Vec<[usize; 2]> {
    let step = heading_step;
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
                let qa = PlanarPose::new(pa.x_m, pa.y_m, pa.theta_rad + f64::from(i) * step(sa));
                let qc = PlanarPose::new(pc.x_m, pc.y_m, pc.theta_rad + f64::from(j) * step(sc));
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

/// The turn after which the camera sees a box the same: a quarter turn for a square (sides
/// within [`AMBIGUOUS_SIDES_FRACTION`]), else a half turn.
fn heading_step(s: &crate::push::BoxSize) -> f64 {
    let long = s.length_m.max(s.width_m);
    if (s.length_m - s.width_m).abs() < AMBIGUOUS_SIDES_FRACTION * long {
        std::f64::consts::FRAC_PI_2
    } else {
        std::f64::consts::PI
    }
}

/// The progress line of a pair [`mend_headings_on_hinges`] mended.
fn mended_message(a: usize, c: usize) -> String {
    format!(
        "the headings of boxes {a} and {c} read again to fit their hinge (the prediction had picked a flipped one)"
    )
}

fn world_stop(e: WorldError) -> StopReason {
    match e {
        WorldError::Fault(m) | WorldError::Refused(m) => StopReason::Fault { message: m },
        WorldError::Stopped(m) => StopReason::Stopped { message: m },
    }
}

/// The executor's state between iterations.
struct Run {
    n: usize,
    models: Vec<LearnedViscous>,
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

impl Run {
    /// Every configuration observed so far: the first, then the one after each push.
    fn seen(&self) -> Vec<&[PlanarPose]> {
        std::iter::once(self.first.as_slice())
            .chain(self.history.iter().map(|h| h.after.as_slice()))
            .collect()
    }

    fn errors(&self, task: &Problem) -> Vec<(f64, f64)> {
        self.obs
            .iter()
            .zip(&task.goal)
            .zip(&task.sizes)
            .map(|((p, g), s)| pose_error(p, g, *s))
            .collect()
    }

    fn progress(&self, task: &Problem, cfg: &ExecConfig, message: String) -> Progress {
        Progress {
            pushes: self.pushes,
            max_pushes: cfg.max_pushes,
            replans: self.replans,
            errors: self.errors(task),
            c_m: self.models.iter().map(|m| m.estimate().c_m).collect(),
            message,
        }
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

/// Whether every box of `a` is within the thresholds of `b`; a member of one of `hinges` within
/// [`HINGED_REPLAN_FACTOR`] times them.
fn close(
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
                HINGED_REPLAN_FACTOR
            } else {
                1.0
            };
            let (e, r) = pose_error(p, q, *s);
            e <= f * cfg.replan_position_m && r <= f * cfg.replan_angle_rad
        })
}

/// Runs the execution loop (paper IV-C) on `world` until every box of `task` is within its
/// tolerance or a [`StopReason`] ends it; `progress` is called after every push and replan.
/// `task.start` is ignored: the first observation replaces it.
///
/// Each iteration is one push, so at most [`ExecConfig::max_pushes`] pushes; replanning without
/// a push in between is bounded too (three in a row end the run with
/// [`StopReason::NoPlan`]).
pub fn execute<W: World + ?Sized, R: Reach + ?Sized>(
    world: &mut W,
    task: &Problem,
    reach: &R,
    cfg: &ExecConfig,
    progress: &mut dyn FnMut(&Progress),
) -> ExecReport {
    execute_hinged(world, task, &[], reach, cfg, progress)
}

/// [`execute`] with known hinges (from the hinge detector): every plan and every push treats
/// a hinged pair as one articulated object ([`crate::rrt::plan_hinged`], [`steer_hinged`]),
/// predicted with the hinge's pair model whose viscous parameters are refreshed from the two boxes' learned
/// models before each planning round (the anchor and the bend limits as given). A push of a
/// hinged box is expected to move its partner as predicted and is not learned from by the
/// single-box models (they would take the partner's drag for the box's own friction); the
/// pair's own learner ([`crate::PairEkf`]) is not wired in yet. With no hinges this is
/// [`execute`].
pub fn execute_hinged<W: World + ?Sized, R: Reach + ?Sized>(
    world: &mut W,
    task: &Problem,
    hinges: &[Hinge],
    reach: &R,
    cfg: &ExecConfig,
    progress: &mut dyn FnMut(&Progress),
) -> ExecReport {
    execute_inner(world, task, hinges, None, reach, cfg, progress)
}

/// A hinge as a detector reports it: the two boxes and the anchor in the world, at the
/// observation the detector was last given.
pub type ReportedHinge = ([usize; 2], [f64; 2]);

/// A hinge detector fed one observation at a time ([`execute_detecting`]).
pub type Detect<'a> = dyn FnMut(&[PlanarPose]) -> Vec<ReportedHinge> + 'a;

/// [`execute_hinged`] learning the hinges on the way: `detect` is given the first observation
/// and the observation after every push (in order, one call each; a hinge detector fed frame
/// by frame) and returns every hinge it believes in so far. A reported hinge between two boxes
/// not yet in one becomes a [`Hinge`] at once: [`HingedPair::from_world_anchor`] with the
/// latest observed poses and the boxes' learned models, bend limits from
/// [`detected_bend_limits`] (grown to every bend seen later), and the plan is dropped, so the
/// next push is planned with it.
/// A hinge on a box already hinged (a chain) is not used: the planner handles one hinge per
/// box.
pub fn execute_detecting<W: World + ?Sized, R: Reach + ?Sized>(
    world: &mut W,
    task: &Problem,
    reach: &R,
    cfg: &ExecConfig,
    detect: &mut dyn FnMut(&[PlanarPose]) -> Vec<ReportedHinge>,
    progress: &mut dyn FnMut(&Progress),
) -> ExecReport {
    execute_inner(world, task, &[], Some(detect), reach, cfg, progress)
}

/// Margin the bend limits of a detected hinge keep between the two boxes, m.
pub const DETECTED_BEND_MARGIN_M: f64 = 0.002;

/// How far beyond the bends the camera has told a detected pair's boxes apart at (and the
/// goal's bend) its planned bends may go, rad.
pub const SEEN_BEND_SLACK_RAD: f64 = 0.0;

/// The bends of `[a, b]` in the observed configurations `seen` (unwrapped around `bend`), with
/// the goal's bend: their hull grown by [`SEEN_BEND_SLACK_RAD`].
fn seen_bend_hull(
    seen: &[&[PlanarPose]],
    goal: &[PlanarPose],
    [a, b]: [usize; 2],
    bend: f64,
) -> [f64; 2] {
    let near = |x: f64| bend + crate::learner::wrap(x - bend);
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
    [hull[0] - SEEN_BEND_SLACK_RAD, hull[1] + SEEN_BEND_SLACK_RAD]
}

/// The hinge between boxes `a` and `b` as the executor plans with it: the pair built at the
/// observation `obs` with the anchor `anchor` (world) and the members' models `params`, with
/// the bend limits of [`detected_bend_limits`] (the seen bends in `seen`, the goal `task.goal`).
/// `None` when the pair cannot be built (ids or slices that do not fit, footprints that already
/// collide at the observed bend).
#[must_use]
pub fn hinge_at(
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
    let range = detected_bend_limits(&pair, obs, seen, [a, b], task)?;
    Some(Hinge {
        boxes: [a, b],
        pair: pair.with_bend_limits(range),
    })
}

/// The bend limits of a detected hinge `[a, b]` modelled by `pair`, at the observation `obs`:
/// the range about the observed bend that keeps [`DETECTED_BEND_MARGIN_M`] between the
/// modelled footprints (no margin if the boxes are closer than that), cut to the hull of the
/// bends in `seen` and the goal's (grown by [`SEEN_BEND_SLACK_RAD`]). `None` when the
/// footprints collide at the observed bend.
#[must_use]
pub fn detected_bend_limits(
    pair: &HingedPair,
    obs: &[PlanarPose],
    seen: &[&[PlanarPose]],
    [a, b]: [usize; 2],
    task: &Problem,
) -> Option<BendRange> {
    let (pa, pb) = (obs.get(a)?, obs.get(b)?);
    let bend = pb.theta_rad - pa.theta_rad;
    let range = pair
        .bend_range(bend, DETECTED_BEND_MARGIN_M)
        .or_else(|_| pair.bend_range(bend, 0.0))
        .ok()?;
    let [lo, hi] = seen_bend_hull(seen, &task.goal, [a, b], bend);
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

/// Grows the bend limits of the detected hinges `known` to the bends the run has seen since
/// they were adopted ([`detected_bend_limits`] at the run's observation): a bend the camera has
/// seen is one the real pair reaches with its boxes apart, so a model that locks short of it
/// mispredicts every push that bends the pair further, and a plan from it starts outside its
/// own limits (`gen-8-4` and `gen-8-6` ended on "no plan" so, their starts 0.08 and 0.9 rad
/// beyond the limits fixed when their hinges were adopted; with the limits grown, `gen-8-6`'s
/// case planned on 3 of 3 seeds in about 10 ms and `gen-8-4`'s on 2 of 3, in 1 s and 60 s). A
/// hinge whose footprints collide at the observed bend keeps its
/// limits.
fn grow_seen_bends(known: &mut [Hinge], run: &Run, task: &Problem) {
    let seen = run.seen();
    for h in known {
        if let Some(range) = detected_bend_limits(&h.pair, &run.obs, &seen, h.boxes, task) {
            h.pair = h.pair.with_bend_limits(range);
        }
    }
}

/// Adds the hinges of `reported` that are new and usable to `known`, built at the run's current
/// observation with its models; the boxes of those added. A new hinge's bend limits are
/// [`detected_bend_limits`] of the bends the run has seen ([`Run::seen`]): the footprints come
/// from the camera (a millimetre or two short) and the anchor from the detector, so the
/// modelled gap at a bend can be several millimetres more than the real one, while a bend the
/// camera has seen is one at which it tells the two boxes apart.
fn adopt_hinges(
    known: &mut Vec<Hinge>,
    reported: &[ReportedHinge],
    run: &Run,
    task: &Problem,
) -> Vec<[usize; 2]> {
    let (obs, models) = (run.obs.as_slice(), run.models.as_slice());
    let seen = run.seen();
    let mut added = Vec::new();
    for &([a, b], anchor) in reported {
        if a.max(b) >= models.len()
            || !anchor.iter().all(|v| v.is_finite())
            || known
                .iter()
                .any(|h| h.boxes.contains(&a) || h.boxes.contains(&b))
        {
            continue;
        }
        let Some(hinge) = hinge_at(
            obs,
            &seen,
            [a, b],
            anchor,
            task,
            [models[a].model(), models[b].model()],
        ) else {
            continue;
        };
        known.push(hinge);
        added.push([a, b]);
    }
    added
}

/// A box with another box closer than this (footprint to footprint) at the first observation
/// gets one exploratory push before the first plan when the executor detects hinges, m.
pub const EXPLORE_NEIGHBOUR_M: f64 = 0.03;

/// The turn an exploratory push steers toward, rad. 0.1 bent heavy-partner pairs of generated
/// scenarios by 2-4 degrees in four pushes, too little for the detector's anchor sigma gate (9
/// of 30 found); with 0.25 the pair's relative angle spans 20-89 degrees over the first four
/// pushes and the hinge is reported at the third (29 of 30) or fourth (`planner/NOTES.md`).
pub const EXPLORE_TURN_RAD: f64 = 0.25;

/// Exploratory pushes before the first plan, at most.
pub const EXPLORE_PUSHES: usize = 4;

/// Exploratory pushes before the first plan ([`execute_detecting`]): while some box with a
/// neighbour within [`EXPLORE_NEIGHBOUR_M`] (at the first observation) has no known hinge, up
/// to [`EXPLORE_PUSHES`] pushes of the first such box, each toward its pose turned by
/// [`EXPLORE_TURN_RAD`]: one way, back, back again, and one way (a turning push shows a hinge:
/// the partner follows at the anchor; the relative angle visits several distinct values, which
/// a detector wants). The detector sees each result and a reported hinge is adopted at once.
/// Not learned from: a hinged box does not move like a single box.
#[allow(clippy::too_many_arguments)]
fn explore<W: World + ?Sized, R: Reach + ?Sized>(
    world: &mut W,
    task: &Problem,
    cfg: &ExecConfig,
    run: &mut Run,
    known: &mut Vec<Hinge>,
    banned: &Banned<'_, R>,
    detect: &mut dyn FnMut(&[PlanarPose]) -> Vec<ReportedHinge>,
    progress: &mut dyn FnMut(&Progress),
) -> Result<(), StopReason> {
    let n = run.n;
    if task.goal.len() != n || run.obs.len() != n {
        return Ok(());
    }
    let fp = |c: &[PlanarPose], i: usize| Footprint::new(c[i], task.sizes[i]);
    let crowded: Vec<usize> = (0..n)
        .filter(|&i| {
            (0..n).any(|j| {
                j != i && separation(&fp(&run.obs, i), &fp(&run.obs, j)) < EXPLORE_NEIGHBOUR_M
            })
        })
        .collect();
    for k in 0..EXPLORE_PUSHES {
        let open: Vec<usize> = crowded
            .iter()
            .copied()
            .filter(|i| !known.iter().any(|h| h.boxes.contains(i)))
            .collect();
        if open.is_empty() || run.pushes >= cfg.max_pushes {
            break;
        }
        let i = open[0];
        let turn = if matches!(k % 4, 0 | 3) {
            EXPLORE_TURN_RAD
        } else {
            -EXPLORE_TURN_RAD
        };
        let problem = Problem {
            start: run.obs.clone(),
            ..task.clone()
        };
        // Without the long push: an exploratory push turns the box a little, and the
        // detector's evidence (EXPLORE_TURN_RAD) was measured with these pushes.
        let rrt = RrtConfig {
            seed: cfg.rrt.seed,
            long_push_factor: 1.0,
            ..cfg.rrt
        };
        let Ok(frozen) = run
            .models
            .iter()
            .zip(&task.sizes)
            .map(|(m, s)| PlanningModel::snapshot(m, *s, &rrt))
            .collect::<Result<Vec<_>, _>>()
        else {
            return Ok(());
        };
        let mut stats = crate::problem::PlanStats::default();
        let step = [turn, -turn].iter().find_map(|d| {
            let mut targets = run.obs.clone();
            targets[i].theta_rad += d;
            steer_hinged(
                &problem, known, &frozen, banned, &run.obs, i, &targets, &rrt, &mut stats,
            )
        });
        let Some(step) = step else {
            continue;
        };
        match world.push(&step) {
            Ok(_) => {}
            Err(WorldError::Refused(_)) => continue,
            Err(e) => return Err(world_stop(e)),
        }
        run.pushes += 1;
        run.box_pushes[i] += 1;
        let before = run.obs.clone();
        let after = observe_checked(world, n)?;
        let mut expected = before.clone();
        expected[i] = step.config[i];
        let mut after = disambiguate_axes(after, &expected, &task.sizes);
        for [a, c] in mend_headings_on_hinges(&mut after, known, &task.sizes) {
            progress(&run.progress(task, cfg, mended_message(a, c)));
        }
        run.history.push(ExecutedPush {
            index: run.pushes,
            box_id: i,
            predicted: step.config[i],
            step,
            before,
            after: after.clone(),
            replanned: false,
        });
        run.obs = after;
        let reported = detect(&run.obs);
        let mut msg = format!(
            "push {}: exploratory push of box {i} (a neighbour within {:.0} mm)",
            run.pushes,
            EXPLORE_NEIGHBOUR_M * 1e3
        );
        for [a, c] in adopt_hinges(known, &reported, run, task) {
            msg.push_str(&format!(
                "; a hinge between boxes {a} and {c}: plan with it"
            ));
        }
        progress(&run.progress(task, cfg, msg));
    }
    Ok(())
}

fn execute_inner<W: World + ?Sized, R: Reach + ?Sized>(
    world: &mut W,
    task: &Problem,
    hinges: &[Hinge],
    mut detect: Option<&mut Detect<'_>>,
    reach: &R,
    cfg: &ExecConfig,
    progress: &mut dyn FnMut(&Progress),
) -> ExecReport {
    let n = task.sizes.len();
    let mut known: Vec<Hinge> = hinges.to_vec();
    let mut models = Vec::with_capacity(n);
    let mut model_error = None;
    for (i, s) in task.sizes.iter().enumerate() {
        match LearnedViscous::for_box(cfg.estimator, s.length_m, s.width_m, cfg.mass_guess_kg) {
            Ok(m) => models.push(m),
            Err(e) => {
                model_error.get_or_insert(format!("box {i}: {e}"));
            }
        }
    }
    let mut run = Run {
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
    };
    if let Some(message) = model_error {
        return run.report(task, StopReason::NoPlan { message });
    }
    if task.goal.len() != n {
        let message = format!("the task has {n} boxes but {} goals", task.goal.len());
        return run.report(task, StopReason::NoPlan { message });
    }
    match observe_checked(world, n) {
        Ok(o) => {
            run.first.clone_from(&o);
            run.obs = o;
        }
        Err(reason) => return run.report(task, reason),
    }
    if let Some(d) = detect.as_mut() {
        let reported = d(&run.obs);
        adopt_hinges(&mut known, &reported, &run, task);
    }
    let mut banned = Banned {
        inner: reach,
        paths: Vec::new(),
    };
    if let Some(d) = detect.as_mut()
        && let Err(reason) = explore(
            world, task, cfg, &mut run, &mut known, &banned, &mut **d, progress,
        )
    {
        return run.report(task, reason);
    }
    let mut refused = 0u32;
    let mut idle_replans = 0u32;
    // The current plan, the index of its next step, and whether no push happened since it was
    // made.
    let mut current: Option<(Plan, usize, bool)> = None;
    // After a "no plan" that [`toward_goal`] answered: push toward the goal, without planning,
    // for as long as some push is predicted to get closer.
    let mut greedy = false;
    let reason = loop {
        if run
            .obs
            .iter()
            .zip(&task.goal)
            .zip(&task.sizes)
            .all(|((p, g), s)| task.tolerance.reached(p, g, *s))
        {
            break StopReason::Success;
        }
        if run.pushes >= cfg.max_pushes {
            break StopReason::PushBudget;
        }
        if idle_replans >= 3 {
            break StopReason::NoPlan {
                message: format!(
                    "{idle_replans} replans in a row without a push that makes progress"
                ),
            };
        }
        let problem = Problem {
            start: run.obs.clone(),
            ..task.clone()
        };
        let rrt = RrtConfig {
            seed: cfg.rrt.seed.wrapping_add(u64::from(run.replans)),
            ..cfg.rrt
        };
        let frozen: Result<Vec<PlanningModel>, _> = run
            .models
            .iter()
            .zip(&task.sizes)
            .map(|(m, s)| PlanningModel::snapshot(m, *s, &rrt))
            .collect();
        let frozen = match frozen {
            Ok(f) => f,
            Err(e) => {
                break StopReason::NoPlan {
                    message: format!("a learned model is unusable: {e}"),
                };
            }
        };
        // A hinge the observation contradicts (its anchor's images in the two boxes apart by
        // more than the planner accepts at a start) was a wrong detection or a wrong anchor:
        // it is dropped with its pair filter, so the run plans without it instead of ending on
        // an invalid start. The detector may report it again; it is then adopted afresh at the
        // observation of that time.
        // (First the members' headings are read to fit their hinge where a reading does.)
        let _ = mend_headings_on_hinges(&mut run.obs, &known, &task.sizes);
        let before = known.len();
        known.retain(|h| {
            let [a, c] = h.boxes;
            // Out-of-range boxes stay for the planner to refuse with its message.
            let (Some(&pa), Some(&pc)) = (run.obs.get(a), run.obs.get(c)) else {
                return true;
            };
            let gap = h.pair.anchor_gap_m(&[pa, pc]);
            if gap > START_ANCHOR_TOLERANCE_M || !gap.is_finite() {
                run.pairs.retain(|(k, _)| *k != h.boxes);
                let msg = format!(
                    "the hinge between boxes {a} and {c} is dropped: its anchor's images are {:.1} mm apart",
                    gap * 1e3
                );
                progress(&run.progress(task, cfg, msg));
                return false;
            }
            true
        });
        if known.len() != before {
            current = None;
        }
        if detect.is_some() {
            grow_seen_bends(&mut known, &run, task);
        }
        let mut live: Vec<Hinge> = known.clone();
        for h in &mut live {
            if let Some((_, f)) = run.pairs.iter().find(|(k, _)| *k == h.boxes)
                && let Ok(pair) = h.pair.with_params(f.model().params)
            {
                h.pair = pair;
                continue;
            }
            let [a, c] = h.boxes;
            if let (Some(ma), Some(mc)) = (run.models.get(a), run.models.get(c))
                && let Ok(pair) = h.pair.with_params([ma.model(), mc.model()])
            {
                h.pair = pair;
            }
        }
        // A plan that needs more than half the pushes left will not survive the pair's misses
        // and replans: look for a shorter one.
        let prefer = (cfg.max_pushes.saturating_sub(run.pushes) / 2) as usize;
        let mut toward = None;
        if current.is_none() && greedy && cfg.toward_goal_without_plan {
            toward = toward_goal(&problem, &live, &frozen, &banned, &rrt);
            greedy = toward.is_some();
        }
        let (p, k, fresh) = match (current.take(), toward) {
            (Some(c), _) => c,
            (None, Some(step)) => {
                let msg = format!("one more push of box {} toward the goal", step.box_id);
                progress(&run.progress(task, cfg, msg));
                (one_push_plan(&run.obs, step), 0, true)
            }
            (None, None) => {
                let planned =
                    plan_retrying(&problem, &live, &frozen, &banned, &rrt, prefer, &|| {
                        world.stop_requested()
                    });
                let fallback = match &planned {
                    Err(PlanError::NoPlan { .. }) if cfg.toward_goal_without_plan => {
                        toward_goal(&problem, &live, &frozen, &banned, &rrt)
                    }
                    _ => None,
                };
                match (planned, fallback) {
                    (Ok(p), _) => {
                        run.plans.push(p.clone());
                        let msg = format!("planned {} pushes", p.steps.len());
                        progress(&run.progress(task, cfg, msg));
                        (p, 0, true)
                    }
                    (Err(e), Some(step)) => {
                        run.replans += 1;
                        greedy = true;
                        let msg = format!("{e}; one push of box {} toward the goal", step.box_id);
                        progress(&run.progress(task, cfg, msg));
                        (one_push_plan(&run.obs, step), 0, true)
                    }
                    (Err(e @ PlanError::Stopped { .. }), None) => {
                        break StopReason::Stopped {
                            message: format!("while planning: {e}"),
                        };
                    }
                    (Err(e), None) => {
                        run.failed_planning = Some(Box::new(PlanningCase {
                            problem: problem.clone(),
                            hinges: live.clone(),
                            models: frozen.clone(),
                            refused_paths_m: banned.paths.clone(),
                            rrt,
                            prefer_steps: prefer,
                        }));
                        break StopReason::NoPlan {
                            message: e.to_string(),
                        };
                    }
                }
            }
        };
        let Some(next) = p.steps.get(k) else {
            // Used up short of the task's tolerance: plan again from here.
            run.replans += 1;
            idle_replans += 1;
            continue;
        };
        let target = &next.config;
        // The boxes away from their pose in the next planned configuration, farthest first
        // (metric of the planner); the farthest one some push brings closer is pushed. Every
        // box is tried before a replan: of a hinged pair the partner is often the box the
        // plan's step moves most, and only a push of the member the plan pushes brings it there.
        let away = farthest_first(
            &run.obs,
            target,
            &task.sizes,
            rrt.angle_weight_m_per_rad,
            |_, d| d >= 1e-3,
        );
        if away.is_empty() {
            // Already there: the plan's step is done.
            current = Some((p, k + 1, fresh));
            continue;
        }
        let mut stats = crate::problem::PlanStats::default();
        // A push toward the goal was chosen from these very poses for the goal: it is made as
        // it is (steered again toward its predicted end, another box's push may come closer to
        // that end and no closer to the goal).
        let step = if greedy && fresh && k == 0 && p.start == run.obs {
            Some(next.clone())
        } else {
            away.iter()
                .find_map(|&i| {
                    steer_hinged(
                        &problem, &live, &frozen, &banned, &run.obs, i, target, &rrt, &mut stats,
                    )
                })
                .or_else(|| (fresh && p.start == run.obs).then(|| next.clone()))
        };
        let Some(step) = step else {
            run.replans += 1;
            idle_replans += 1;
            let msg = format!(
                "no push brings box {} closer to its planned pose: replan",
                away[0]
            );
            progress(&run.progress(task, cfg, msg));
            continue;
        };
        let b = step.box_id;
        let feedback = match world.push(&step) {
            Ok(f) => f,
            Err(WorldError::Refused(m)) => {
                refused += 1;
                if refused > cfg.max_refused {
                    break StopReason::NoPlan {
                        message: format!("the arm refused {refused} pushes; the last: {m}"),
                    };
                }
                if let (Some(a), Some(z)) = (step.pusher_path_m.first(), step.pusher_path_m.last())
                {
                    banned.paths.push((*a, *z));
                }
                run.replans += 1;
                let msg = format!("the arm refused a push of box {b} ({m}): replan");
                progress(&run.progress(task, cfg, msg));
                continue;
            }
            Err(e) => break world_stop(e),
        };
        run.pushes += 1;
        run.box_pushes[b] += 1;
        idle_replans = 0;
        let before = run.obs.clone();
        let after = match observe_checked(world, n) {
            Ok(o) => o,
            Err(reason) => break reason,
        };
        // What the robot expects: box b where its push was predicted to end, the others where
        // they were.
        let partner = live
            .iter()
            .find(|h| h.boxes.contains(&b))
            .map(|h| h.boxes[usize::from(h.boxes[0] == b)]);
        let mut expected = before.clone();
        expected[b] = step.config[b];
        if let Some(o) = partner {
            expected[o] = step.config[o];
        }
        let mut after = disambiguate_axes(after, &expected, &task.sizes);
        for [a, c] in mend_headings_on_hinges(&mut after, &live, &task.sizes) {
            progress(&run.progress(task, cfg, mended_message(a, c)));
        }
        let force = feedback.mean_force_n.filter(|f| f.is_finite() && *f > 0.0);
        // A push whose outcome is far outside anything a push does (the pusher slid off a
        // corner, the box hit another) would corrupt the estimate: not learned from.
        let predicted = step.config[b];
        let (e_pred, a_pred) = pose_error(&after[b], &predicted, task.sizes[b]);
        let travel = step.push.pusher_travel_m();
        let outlier =
            e_pred > OUTLIER_TRAVEL_FRACTION * travel.max(0.01) || a_pred > OUTLIER_ANGLE_RAD;
        let learned = if outlier {
            Err(crate::error::PlannerError::IllConditioned {
                what: "the box did not move like a push (contact lost?)",
            })
        } else if let Some(h) = live.iter().find(|h| h.boxes.contains(&b)) {
            learn_pair(&mut run.pairs, h, b, &before, &after, &step.push, force).map(|()| None)
        } else {
            learn_step(
                &mut run.models[b],
                &step.push,
                &Observation {
                    pose: after[b],
                    mean_force_n: force,
                },
            )
            .or_else(|_| {
                learn_step(
                    &mut run.models[b],
                    &step.push,
                    &Observation {
                        pose: after[b],
                        mean_force_n: None,
                    },
                )
            })
            .map(Some)
        };
        if let Ok(Some(rep)) = &learned {
            let record = PushRecord::new(run.records[b].len() + 1, rep, &run.models[b].estimate());
            run.records[b].push(record);
        }
        let on_plan = close(task, cfg, &live, &after, target);
        current = on_plan.then_some((p, k + 1, false));
        if !on_plan {
            run.replans += 1;
        }
        let (e, a) = (e_pred, a_pred);
        run.history.push(ExecutedPush {
            index: run.pushes,
            box_id: b,
            step,
            before,
            after: after.clone(),
            predicted,
            replanned: !on_plan,
        });
        run.obs = after;
        let mut adopted = String::new();
        if let Some(d) = detect.as_mut() {
            let reported = d(&run.obs);
            for [a, c] in adopt_hinges(&mut known, &reported, &run, task) {
                adopted.push_str(&format!(
                    "; a hinge between boxes {a} and {c}: replan with it"
                ));
            }
            if !adopted.is_empty() && current.take().is_some() {
                run.replans += 1;
            }
        }
        let msg = format!(
            "push {} of box {b}: {:.1} mm, {:.1} deg from its prediction{}{}{}",
            run.pushes,
            e * 1e3,
            a.to_degrees(),
            match (&learned, partner) {
                _ if outlier => ", an outlier: not learned".to_owned(),
                (Err(_), _) => ", not learned".to_owned(),
                (Ok(None), Some(o)) => run
                    .pairs
                    .iter()
                    .find(|(k, _)| k.contains(&b))
                    .map(|(k, f)| {
                        let e = f.estimate();
                        format!(
                            ", learned with box {o}: c {:.1} mm (box {}), {:.1} mm (box {}), \
                             box {o}'s friction load {:.2} times box {b}'s",
                            e.c_m[0] * 1e3,
                            k[0],
                            e.c_m[1] * 1e3,
                            k[1],
                            if k[0] == b {
                                e.alpha1_ratio
                            } else {
                                e.alpha1_ratio.recip()
                            }
                        )
                    })
                    .unwrap_or_default(),
                _ => String::new(),
            },
            if on_plan {
                ""
            } else {
                "; off the plan: replan"
            },
            adopted
        );
        progress(&run.progress(task, cfg, msg));
    };
    run.report(task, reason)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::push::BoxSize;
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
        assert!(close(&task, &cfg, &hinges, &member_off, &plan));
        assert!(!close(&task, &cfg, &[], &member_off, &plan));
        assert!(!close(&task, &cfg, &hinges, &free_off, &plan));
        // ... and the angle alike (0.2 rad against 0.1 and 0.25).
        let mut turned = plan.clone();
        turned[0].theta_rad += 0.2;
        assert!(close(&task, &cfg, &hinges, &turned, &plan));
        assert!(!close(&task, &cfg, &[], &turned, &plan));
        // Beyond the wider thresholds a member replans too.
        member_off[1].x_m += 0.01;
        assert!(!close(&task, &cfg, &hinges, &member_off, &plan));
    }

    #[test]
    fn hinged_plans_restart_with_doubling_budgets_up_to_their_own_total() {
        assert_eq!(plan_budgets(false, 20_000), vec![20_000; 3]);
        let b = plan_budgets(true, 20_000);
        assert_eq!(
            b,
            vec![
                500, 1000, 2000, 4000, 8000, 16_000, 20_000, 20_000, 20_000, 8500
            ],
            "{b:?}"
        );
        assert_eq!(b.iter().sum::<u64>(), 100_000);
        // A budget below the first restart's: its own attempts.
        assert_eq!(plan_budgets(true, 100), vec![100; 5]);
        assert_eq!(plan_budgets(true, 1), vec![1; 5]);
        assert!(plan_budgets(true, 0).is_empty());
        assert!(plan_budgets(false, 0).iter().all(|&b| b == 0));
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
        let mended = mend_headings_on_hinges(&mut seen, std::slice::from_ref(&h), &[s, s]);
        assert_eq!(mended, vec![[0, 1]]);
        assert!(h.pair.anchor_gap_m(&[seen[0], seen[1]]) < 1e-9);
        for (q, t) in seen.iter().zip(&truth) {
            let d = (q.theta_rad - t.theta_rad).rem_euclid(std::f64::consts::TAU);
            assert!(d.min(std::f64::consts::TAU - d) < 1e-9, "{q:?} {t:?}");
            assert_eq!((q.x_m, q.y_m), (t.x_m, t.y_m));
        }
        // A consistent reading is left alone.
        let mut same = truth.to_vec();
        assert!(mend_headings_on_hinges(&mut same, std::slice::from_ref(&h), &[s, s]).is_empty());
        assert_eq!(same, truth.to_vec());
        // A member 5 cm away fits no reading: nothing is changed, the caller drops the hinge.
        let mut far = truth.to_vec();
        far[1].x_m += 0.05;
        let before = far.clone();
        assert!(mend_headings_on_hinges(&mut far, std::slice::from_ref(&h), &[s, s]).is_empty());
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
        let (touch, limit) = (range(0.0), range(DETECTED_BEND_MARGIN_M));
        assert!(touch[1] > limit[1] + 0.02, "{touch:?} {limit:?}");
        let at = |bend: f64| {
            let p0 = PlanarPose::new(0.4, 0.0, 0.1);
            vec![p0, pair.other_pose(0, &p0, bend)]
        };
        let task = task_on([0.45, 0.0], [0.5, 0.7], vec![s; 2], at(0.0), at(-0.1));
        let mut run = Run {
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
        grow_seen_bends(&mut known, &run, &task);
        close(&known[0], [-0.1, bent]);
        // An observation at which the modelled footprints overlap (a camera's short footprints,
        // a detector's anchor a few millimetres off) changes nothing.
        run.obs = at(touch[0] - 0.02);
        let mut far = known.clone();
        grow_seen_bends(&mut far, &run, &task);
        assert_eq!(far[0].pair.bend_limits_rad, known[0].pair.bend_limits_rad);
        // Seen bends closer than the collision margin are cut at the margin.
        run.first = at(0.5 * (limit[1] + touch[1]));
        run.obs = at(0.1);
        grow_seen_bends(&mut far, &run, &task);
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
        let mended = mend_headings_on_hinges(&mut seen, std::slice::from_ref(&h), &[r, q]);
        assert_eq!(mended, vec![[0, 1]]);
        assert!(h.pair.anchor_gap_m(&[seen[0], seen[1]]) < 1e-9);
    }
}
