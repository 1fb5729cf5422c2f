//! A world whose physics is the Coulomb reference (`CoulombModel`, each box its own friction on
//! 4 x 4 support points) with camera noise and a force estimate 5 % off: what the executor's
//! tests and its survey run against.

use slp_hal::PlanarPose;
use slp_hal::math::SplitMix64;
use slp_planner::{
    BoxSize, CoulombModel, Edge, Layout, MotionModel, PlanStep, PushFeedback, PushOutcome,
    PusherMotion, World, WorldError,
};

use crate::common::three_boxes;

/// A normal deviate (Box-Muller).
fn gauss(rng: &mut SplitMix64) -> f64 {
    let u1 = rng.next_f64().max(1e-300);
    let u2 = rng.next_f64();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// The Coulomb reference as the world (starting at `three-boxes`' start): each box has its own friction, the simulator's 4 x 4
/// support points; a push is the planned primitive from the TRUE pose, at the offset where the
/// pusher actually lands (its planned start point in the true box's frame); the camera adds 1
/// mm and 0.5 degree of noise; the force estimate is 5 % off.
pub struct CoulombWorld {
    pub truth: Vec<PlanarPose>,
    sizes: Vec<BoxSize>,
    pub physics: Vec<CoulombModel>,
    rng: SplitMix64,
    force_feedback: bool,
}

impl World for CoulombWorld {
    fn observe(&mut self) -> Result<Vec<Option<PlanarPose>>, WorldError> {
        let rng = &mut self.rng;
        Ok(self
            .truth
            .iter()
            .map(|p| {
                Some(PlanarPose::new(
                    p.x_m + 1e-3 * gauss(rng),
                    p.y_m + 1e-3 * gauss(rng),
                    p.theta_rad + 0.5_f64.to_radians() * gauss(rng),
                ))
            })
            .collect())
    }

    fn push(&mut self, step: &PlanStep) -> Result<PushFeedback, WorldError> {
        let b = step.box_id;
        let out = coulomb_push(&self.physics[b], self.truth[b], self.sizes[b], step)?;
        self.truth[b] = out.pose;
        let f = out.mean_force_n * (1.0 + 0.05 * gauss(&mut self.rng));
        Ok(PushFeedback {
            mean_force_n: self.force_feedback.then_some(f),
        })
    }
}

pub fn coulomb_world(seed: u64, force_feedback: bool) -> CoulombWorld {
    let task = three_boxes();
    let mut rng = SplitMix64::new(seed);
    let masses = [0.4, 0.3, 0.5];
    let physics = masses
        .iter()
        .map(|&mass_kg| CoulombModel {
            mu: 0.2 + 0.6 * rng.next_f64(),
            mass_kg,
            layout: Layout::Grid(4),
        })
        .collect();
    CoulombWorld {
        truth: task.start.clone(),
        sizes: task.sizes.clone(),
        physics,
        rng,
        force_feedback,
    }
}

/// The planned push as the Coulomb reference carries it out on the true box: the planned
/// primitive from the box's TRUE pose, at the offset where the pusher actually lands (its
/// planned start point in the true box's frame, kept off the corners).
pub fn coulomb_push(
    physics: &CoulombModel,
    truth: PlanarPose,
    size: BoxSize,
    step: &PlanStep,
) -> Result<PushOutcome, WorldError> {
    let start = *step
        .pusher_path_m
        .first()
        .ok_or_else(|| WorldError::Refused("empty path".into()))?;
    let q = truth.inverse_transform_point(start);
    let edge: Edge = step.push.edge;
    let t = edge.tangent();
    let (_, half) = edge.half_extents(size);
    let u = (q[0] * t[0] + q[1] * t[1]).clamp(-0.95 * half, 0.95 * half);
    let PusherMotion::BodyNormal { .. } = step.push.motion else {
        return Err(WorldError::Refused("not a normal push".into()));
    };
    let push = slp_planner::Push {
        start: truth,
        offset_m: u,
        ..step.push
    };
    Ok(physics
        .predict(&push)
        .map_err(|e| WorldError::Fault(e.to_string()))?
        .outcome)
}
