//! The hinged fixture the RRT's tests and its survey share: `hinged-pair` with a third box to
//! cross its way, fixed viscous models, and the independent check of a hinged plan (see
//! `rrt_hinged.rs`'s module doc).
#![allow(clippy::needless_range_loop)]

use slp_hal::PlanarPose;
use slp_planner::geometry::{Footprint, separation};
use slp_planner::hinged::PairPush;
use slp_planner::problem::Hinge;
use slp_planner::{Annulus, BoxSize, HingedPair, Plan, PlanningModel, Problem, Tolerance, Viscous};

use crate::common::TABLE;

pub const REACH: Annulus = Annulus {
    inner_m: 0.2,
    outer_m: 0.78,
};

pub fn visc(s: BoxSize) -> Viscous {
    let c = 0.38 * s.length_m.hypot(s.width_m);
    Viscous::new(200.0, 200.0 * c * c).unwrap()
}

/// `hinged-pair` (assets/scenarios/hinged-pair.toml) with a third box that has to cross the
/// pair's way.
pub fn problem() -> (Problem, Hinge) {
    let s = BoxSize::new(0.08, 0.05);
    let third = BoxSize::new(0.06, 0.06);
    let problem = Problem {
        sizes: vec![s, s, third],
        start: vec![
            PlanarPose::new(0.35, 0.10, 0.0),
            PlanarPose::new(0.435, 0.10, 0.0),
            PlanarPose::new(0.55, -0.05, 0.0),
        ],
        goal: vec![
            PlanarPose::new(0.45, -0.10, -0.3),
            PlanarPose::new(0.531_204, -0.125_119, -0.3),
            PlanarPose::new(0.40, 0.20, 0.2),
        ],
        table: TABLE,
        tolerance: Tolerance {
            position_m: 0.01,
            angle_rad: 0.087,
        },
        pusher_radius_m: 0.015,
    };
    let pair = HingedPair::new([s, s], [[0.038, 0.0], [-0.047, 0.0]], [visc(s), visc(s)]).unwrap();
    let range = pair.bend_range(0.0, 0.002).unwrap();
    let hinge = Hinge {
        boxes: [0, 1],
        pair: pair.with_bend_limits(range),
    };
    (problem, hinge)
}

pub fn models(p: &Problem) -> Vec<PlanningModel> {
    p.sizes
        .iter()
        .map(|s| PlanningModel::fixed(visc(*s)))
        .collect()
}

/// Whether two footprints share an interior point, by sampling a grid over `a` (shrunk by
/// `eps`) and testing each point against `b`.
fn brute_overlap(a: &Footprint, b: &Footprint, eps: f64) -> bool {
    let k = 40;
    let (hx, hy) = (0.5 * a.size.length_m - eps, 0.5 * a.size.width_m - eps);
    for i in 0..=k {
        for j in 0..=k {
            let bx = -hx + 2.0 * hx * f64::from(i) / f64::from(k);
            let by = -hy + 2.0 * hy * f64::from(j) / f64::from(k);
            let q = b
                .pose
                .inverse_transform_point(a.pose.transform_point([bx, by]));
            if q[0].abs() < 0.5 * b.size.length_m - eps && q[1].abs() < 0.5 * b.size.width_m - eps {
                return true;
            }
        }
    }
    false
}

/// The planner checks the clearance at sampled instants (every `path_step_m` = 1 cm of pusher
/// travel); between them a member turning past box 2 may dip below it by a little (0.03 mm
/// seen). The check here samples 20 instants per push and allows this much.
const SAMPLING_SLACK_M: f64 = 5e-4;

/// The independent check of a hinged plan (see the module doc); returns the largest anchor gap
/// seen, m.
pub fn check_hinged_plan(problem: &Problem, hinge: &Hinge, plan: &Plan) -> Result<f64, String> {
    let pair = &hinge.pair;
    let [a, b] = hinge.boxes;
    let n = problem.sizes.len();
    let mut prev = plan.start.clone();
    let mut worst_gap: f64 = 0.0;
    // Clearance the planner keeps from box 2: 1 cm, or half the goal gap if smaller.
    let fp = |c: &[PlanarPose], i: usize| Footprint::new(c[i], problem.sizes[i]);
    for (k, step) in plan.steps.iter().enumerate() {
        let s = k + 1;
        if step.config.len() != n {
            return Err(format!("step {s}: {} poses", step.config.len()));
        }
        let pushed = step.box_id;
        for i in 0..n {
            let moves = i == pushed || (hinge.boxes.contains(&pushed) && hinge.boxes.contains(&i));
            if !moves && step.config[i] != prev[i] {
                return Err(format!("step {s}: box {i} moved but was not pushed"));
            }
        }
        if step.push.start != prev[pushed] {
            return Err(format!("step {s}: the push does not start at box {pushed}"));
        }
        let d = fp(&prev, pushed).distance_to_point(step.pusher_path_m[0]);
        if (d - problem.pusher_radius_m).abs() > 1e-6 {
            return Err(format!("step {s}: the pusher starts {d} from the box"));
        }
        if hinge.boxes.contains(&pushed) {
            // Re-simulate at 20 instants from the previous configuration.
            let m = usize::from(pushed == b);
            let start = [prev[a], prev[b]];
            for t in 1..=20 {
                let out = pair
                    .simulate(&PairPush {
                        start,
                        pushed: m,
                        edge: step.push.edge,
                        offset_m: step.push.offset_m,
                        motion: step.push.motion,
                        duration_s: step.push.duration_s * f64::from(t) / 20.0,
                        pusher_radius_m: problem.pusher_radius_m,
                    })
                    .map_err(|e| format!("step {s}: {e}"))?;
                let fa = Footprint::new(out.poses[0], problem.sizes[a]);
                let fb = Footprint::new(out.poses[1], problem.sizes[b]);
                if brute_overlap(&fa, &fb, 1e-6) {
                    return Err(format!("step {s}: the members overlap at t = {t}/20"));
                }
                worst_gap = worst_gap.max(pair.anchor_gap_m(&out.poses));
                let third = fp(&prev, 2);
                for f in [&fa, &fb] {
                    if separation(f, &third) < 0.01 - SAMPLING_SLACK_M {
                        return Err(format!(
                            "step {s}: box 2 {:.5} m from a member at t = {t}/20 (before the push {:.5}, {:.5})",
                            separation(f, &third),
                            separation(&fp(&prev, a), &third),
                            separation(&fp(&prev, b), &third)
                        ));
                    }
                }
                if t == 20 {
                    let e = (out.poses[0].x_m - step.config[a].x_m)
                        .hypot(out.poses[0].y_m - step.config[a].y_m)
                        .max(
                            (out.poses[1].x_m - step.config[b].x_m)
                                .hypot(out.poses[1].y_m - step.config[b].y_m),
                        );
                    if e > 1e-9 {
                        return Err(format!("step {s}: the plan's poses are {e} off the model"));
                    }
                }
            }
        } else {
            for i in hinge.boxes {
                if separation(&fp(&step.config, pushed), &fp(&step.config, i)) < 0.01 - 1e-9 {
                    return Err(format!("step {s}: box {pushed} closer than 1 cm to {i}"));
                }
            }
        }
        let gap = pair.anchor_gap_m(&[step.config[a], step.config[b]]);
        worst_gap = worst_gap.max(gap);
        if gap > 1e-3 {
            return Err(format!("step {s}: the anchor's images are {gap} apart"));
        }
        prev.clone_from(&step.config);
    }
    for (i, p) in prev.iter().enumerate() {
        if !problem
            .tolerance
            .reached(p, &problem.goal[i], problem.sizes[i])
        {
            return Err(format!("box {i} ends outside the goal tolerance"));
        }
    }
    Ok(worst_gap)
}
