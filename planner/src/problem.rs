//! The vocabulary of planning (paper section IV): a multi-box push problem, the goal tolerance,
//! the table, the arm's reach as a trait, and a plan as a sequence of one-box pushes.
//!
//! The RRT ([`crate::rrt`]) turns a [`Problem`] into a [`Plan`]; the executor
//! ([`crate::executor`]) runs plans against a world and replans.

use serde::{Deserialize, Serialize};
use slp_hal::PlanarPose;

pub use crate::geometry::Table;
use crate::hinged::HingedPair;
use crate::push::{BoxSize, Push};

/// When a box counts as at its goal.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Tolerance {
    /// Centre distance, metres.
    pub position_m: f64,
    /// Orientation error, radians, modulo the footprint's symmetry ([`angle_error`]).
    pub angle_rad: f64,
}

/// The rotation period of a footprint as a camera sees it: `pi/2` for a square (sides within
/// 2 mm), else `pi`. An overhead camera cannot tell a rectangle from itself turned by `pi`.
#[must_use]
pub fn symmetry_period(size: BoxSize) -> f64 {
    if (size.length_m - size.width_m).abs() < 0.002 {
        std::f64::consts::FRAC_PI_2
    } else {
        std::f64::consts::PI
    }
}

pub use slp_hal::math::angle_error;

/// Position and orientation error of `pose` from `goal` for a box of footprint `size`.
#[must_use]
pub fn pose_error(pose: &PlanarPose, goal: &PlanarPose, size: BoxSize) -> (f64, f64) {
    (
        (pose.x_m - goal.x_m).hypot(pose.y_m - goal.y_m),
        angle_error(pose.theta_rad, goal.theta_rad, symmetry_period(size)),
    )
}

impl Tolerance {
    /// Whether `pose` is within the tolerance of `goal`.
    #[must_use]
    pub fn reached(&self, pose: &PlanarPose, goal: &PlanarPose, size: BoxSize) -> bool {
        let (e, a) = pose_error(pose, goal, size);
        e <= self.position_m && a <= self.angle_rad
    }
}

/// Whether the arm can execute a push: its pusher centre follows `path_m` (world x, y at the push
/// height) after an approach from above its first point. Implemented with the arm's inverse
/// kinematics in the application (`slp::reach`), and by [`Annulus`] for tests and benchmarks.
pub trait Reach {
    /// Whether every point of the path can be reached with the pusher at push height.
    fn reachable(&self, path_m: &[[f64; 2]]) -> bool;
}

/// Reach as a ring about the arm's base axis at the origin: a cheap stand-in for IK.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Annulus {
    /// Closest reachable distance from the base axis, m.
    pub inner_m: f64,
    /// Farthest, m.
    pub outer_m: f64,
}

impl Reach for Annulus {
    fn reachable(&self, path_m: &[[f64; 2]]) -> bool {
        path_m.iter().all(|p| {
            let r = p[0].hypot(p[1]);
            r >= self.inner_m && r <= self.outer_m
        })
    }
}

/// Everything unlimited: for problems where reach does not matter.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Anywhere;

impl Reach for Anywhere {
    fn reachable(&self, _path_m: &[[f64; 2]]) -> bool {
        true
    }
}

/// A multi-box push problem: N boxes (footprints known from the camera), where they are, where
/// they must go, the table and the pusher.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Problem {
    /// Footprint of box `i`.
    pub sizes: Vec<BoxSize>,
    /// Start configuration: pose of box `i`.
    pub start: Vec<PlanarPose>,
    /// Goal configuration.
    pub goal: Vec<PlanarPose>,
    /// The table.
    pub table: Table,
    /// Goal tolerance.
    pub tolerance: Tolerance,
    /// Pusher radius, m.
    pub pusher_radius_m: f64,
}

/// A known hinge between two boxes of a [`Problem`] (from the hinge detector): box
/// `boxes[0]` is the pair's box 0, `boxes[1]` its box 1; `pair` holds both footprints, the
/// anchor in both boxes' axes, the viscous parameters the planner predicts the pair with and,
/// usually, the bend limits ([`HingedPair::with_bend_limits`]) that keep the two boxes apart.
///
/// The planner ([`crate::rrt::plan_hinged`]) treats the two boxes as one articulated object:
/// a push of either moves both (predicted with [`HingedPair::simulate`]), and the two are not
/// kept apart by the clearance (the bend limits do that).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Hinge {
    /// The two boxes (distinct ids of the problem).
    pub boxes: [usize; 2],
    /// The pair's model.
    pub pair: HingedPair,
}

/// One push of a plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanStep {
    /// Which box.
    pub box_id: usize,
    /// The push (its `start` is the box's pose before it, in the plan).
    pub push: Push,
    /// The pusher centre's path during the push, world x, y (at least its first and last
    /// point), as the model predicts it.
    pub pusher_path_m: Vec<[f64; 2]>,
    /// The whole configuration after the push (box `box_id` moved, and its hinged partner when
    /// it has one; the others as before).
    pub config: Vec<PlanarPose>,
}

/// Counters of one planner run (deterministic for a seed, so comparable between runs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct PlanStats {
    /// Expansion attempts.
    pub iterations: u64,
    /// Nodes in the tree at the end (the root included).
    pub nodes: u64,
    /// Calls of the motion model.
    pub propagations: u64,
}

/// A plan: pushes from the start configuration to one within the goal tolerance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    /// The configuration the plan starts from.
    pub start: Vec<PlanarPose>,
    /// The pushes, in order.
    pub steps: Vec<PlanStep>,
    /// What it cost to find.
    pub stats: PlanStats,
}

impl Plan {
    /// The configuration after step `k` (`k == 0`: before any push).
    #[must_use]
    pub fn config_after(&self, k: usize) -> &[PlanarPose] {
        if k == 0 || self.steps.is_empty() {
            &self.start
        } else {
            &self.steps[(k - 1).min(self.steps.len() - 1)].config
        }
    }
}
