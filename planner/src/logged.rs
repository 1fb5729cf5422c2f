//! A push given as what a log records (the box at rest, a timed pusher path) in the planner's
//! terms: the face the pusher meets first, the primitive nearest to what it did, and the pusher
//! track on a uniform clock, so that any learner can predict and learn it along the path.

use slp_hal::PlanarPose;

use crate::PlannerError;
use crate::learner::PusherTrack;
use crate::push::{BoxSize, Edge, Push, PusherMotion};

/// The clock a logged path is resampled on, s.
pub const LOGGED_DT_S: f64 = 0.01;
/// How far inside the pusher's radius a point still counts as not touching, m (rounding of a
/// logged path).
const TOUCH_SLACK_M: f64 = 1e-5;

/// A logged push in the planner's terms.
#[derive(Debug, Clone, PartialEq)]
pub struct LoggedPushPlan {
    /// The primitive: the face touched first, the offset of the first contact along it, the
    /// pusher's mean velocity from contact to the path's end, the time from contact to the end.
    pub push: Push,
    /// The path from its first sample to its last, every [`LOGGED_DT_S`].
    pub track: PusherTrack,
}

/// The face a pusher centre at body point `q` touches, and where along it, if it touches
/// (`radius_m` from the footprint, or inside it).
fn touched(q: [f64; 2], size: BoxSize, radius_m: f64) -> Option<(Edge, f64)> {
    let (hl, hb) = (0.5 * size.length_m, 0.5 * size.width_m);
    let (ex, ey) = (q[0].abs() - hl, q[1].abs() - hb);
    let d = ex.max(0.0).hypot(ey.max(0.0));
    if d > radius_m - TOUCH_SLACK_M {
        return None;
    }
    // The face whose outside the centre is furthest on (a corner counts for the face it is
    // nearer to normal of).
    let edge = if ex >= ey {
        if q[0] > 0.0 { Edge::PosX } else { Edge::NegX }
    } else if q[1] > 0.0 {
        Edge::PosY
    } else {
        Edge::NegY
    };
    let (_, half_edge) = edge.half_extents(size);
    let t = edge.tangent();
    let u = (q[0] * t[0] + q[1] * t[1]).clamp(-half_edge, half_edge);
    Some((edge, u))
}

/// `path` (`[t_s, x_m, y_m]`, times increasing) on the uniform clock [`LOGGED_DT_S`] from its
/// first time to its last, linear in between.
fn resample(path: &[[f64; 3]]) -> Vec<[f64; 2]> {
    let (t0, t1) = (path[0][0], path[path.len() - 1][0]);
    // Rounding of the division must not add a step: 3.5 s is 350 steps, not 351.
    let steps = ((t1 - t0) / LOGGED_DT_S - 1e-9).ceil().max(1.0) as usize;
    let mut out = Vec::with_capacity(steps + 1);
    let mut i = 0;
    for k in 0..=steps {
        let t = (t0 + k as f64 * LOGGED_DT_S).min(t1);
        while i + 2 < path.len() && path[i + 1][0] < t {
            i += 1;
        }
        let (a, b) = (path[i], path[i + 1]);
        let f = ((t - a[0]) / (b[0] - a[0])).clamp(0.0, 1.0);
        out.push([a[1] + f * (b[1] - a[1]), a[2] + f * (b[2] - a[2])]);
    }
    out
}

/// The push of a box of `size` at rest at `start` by a pusher of `radius_m` whose centre
/// follows `path` (`[t_s, x_m, y_m]`); `mu_pusher` is the pusher-box friction the track states
/// for learners that do not learn it. `None` when the pusher never touches the box (the box
/// does not move).
///
/// # Errors
/// A path of fewer than two samples, non-finite or non-increasing times or points, a degenerate
/// size or radius.
pub fn logged_push(
    start: PlanarPose,
    size: BoxSize,
    radius_m: f64,
    path: &[[f64; 3]],
    mu_pusher: f64,
) -> Result<Option<LoggedPushPlan>, PlannerError> {
    size.check()?;
    if !(radius_m.is_finite() && radius_m > 0.0) {
        return Err(PlannerError::BadParameter {
            name: "pusher radius",
            value: radius_m,
            expected: "> 0",
        });
    }
    if path.len() < 2 {
        return Err(PlannerError::BadParameter {
            name: "pusher path samples",
            value: path.len() as f64,
            expected: ">= 2",
        });
    }
    if path.iter().flatten().any(|v| !v.is_finite()) {
        return Err(PlannerError::NotFinite {
            what: "pusher path",
        });
    }
    if path.windows(2).any(|w| w[1][0] <= w[0][0]) {
        return Err(PlannerError::BadParameter {
            name: "pusher path times",
            value: path.len() as f64,
            expected: "increasing",
        });
    }
    let points = resample(path);
    let Some((k, (edge, offset_m))) = points.iter().enumerate().find_map(|(k, p)| {
        touched(start.inverse_transform_point(*p), size, radius_m).map(|e| (k, e))
    }) else {
        return Ok(None);
    };
    let last = points[points.len() - 1];
    let duration_s = ((points.len() - 1 - k) as f64 * LOGGED_DT_S).max(LOGGED_DT_S);
    let velocity_m_s = [
        (last[0] - points[k][0]) / duration_s,
        (last[1] - points[k][1]) / duration_s,
    ];
    let push = Push {
        start,
        size,
        edge,
        offset_m,
        motion: PusherMotion::WorldStraight {
            velocity_m_s,
            mu_pusher,
        },
        duration_s,
        pusher_radius_m: radius_m,
    };
    Ok(Some(LoggedPushPlan {
        push,
        track: PusherTrack {
            points_m: points,
            dt_s: LOGGED_DT_S,
            mu_pusher,
            radius_m,
        },
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{CoulombModel, Layout, MotionModel};

    const SIZE: BoxSize = BoxSize {
        length_m: 0.10,
        width_m: 0.06,
    };

    /// A straight path from `a` to `b` at `speed` m/s, sampled every `dt`.
    fn line(a: [f64; 2], b: [f64; 2], speed: f64, dt: f64) -> Vec<[f64; 3]> {
        let len = (b[0] - a[0]).hypot(b[1] - a[1]);
        let n = (len / speed / dt).ceil() as usize;
        (0..=n)
            .map(|k| {
                let f = k as f64 / n as f64;
                [
                    f * len / speed,
                    a[0] + f * (b[0] - a[0]),
                    a[1] + f * (b[1] - a[1]),
                ]
            })
            .collect()
    }

    #[test]
    fn the_face_touched_first_and_the_offset_are_read_off_the_path_in_body_axes() {
        // The box turned a quarter: its body -y face looks along world +x.
        let start = PlanarPose::new(0.4, 0.1, std::f64::consts::FRAC_PI_2);
        // Approach from world +x... which is body -y; 12 mm along body +x from the middle.
        let body_from = [0.012, -0.06];
        let body_to = [0.012, 0.01];
        let w = |b: [f64; 2]| start.transform_point(b);
        let path = line(w(body_from), w(body_to), 0.02, 0.02);
        let plan = logged_push(start, SIZE, 0.01, &path, 0.3).unwrap().unwrap();
        assert_eq!(plan.push.edge, Edge::NegY);
        // NegY's tangent is +x: the offset is +12 mm.
        assert!(
            (plan.push.offset_m - 0.012).abs() < 1e-9,
            "{}",
            plan.push.offset_m
        );
        // Contact at body y = -0.03 - 0.01 = -0.04, 20 mm into a 70 mm path at 2 cm/s: the
        // push lasts the remaining 3 s, within a resampling step.
        assert!(
            (plan.push.duration_s - 2.5).abs() <= LOGGED_DT_S + 1e-9,
            "{}",
            plan.push.duration_s
        );
        assert!(plan.push.check().is_ok());
        // Resampled at 10 ms, first and last points kept.
        let t = &plan.track.points_m;
        assert_eq!(t.len(), 351);
        assert!(
            (t[0][0] - path[0][1]).abs() < 1e-12
                && (t[350][1] - path[path.len() - 1][2]).abs() < 1e-12
        );
    }

    #[test]
    fn a_path_that_misses_the_box_is_no_push() {
        let start = PlanarPose::new(0.4, 0.1, 0.3);
        let path = line([0.2, 0.3], [0.3, 0.3], 0.02, 0.01);
        assert_eq!(logged_push(start, SIZE, 0.01, &path, 0.3).unwrap(), None);
    }

    #[test]
    fn a_logged_centred_push_is_predicted_like_the_primitive_it_stands_for() {
        // A Coulomb box pushed through its middle on -x: the track's outcome is the straight
        // primitive's (the same law, two integrators).
        let start = PlanarPose::new(0.4, 0.0, 0.0);
        let law = CoulombModel {
            mu: 0.4,
            mass_kg: 0.3,
            layout: Layout::Grid(4),
        };
        let path = line([0.33, 0.0], [0.38, 0.0], 0.02, 0.01);
        let plan = logged_push(start, SIZE, 0.01, &path, 0.0).unwrap().unwrap();
        assert_eq!(plan.push.edge, Edge::NegX);
        let patch = law.patch(SIZE.length_m, SIZE.width_m).unwrap();
        let along = plan.track.simulate(&patch, &plan.push, 0.0).unwrap().pose;
        let primitive = law.predict(&plan.push).unwrap().outcome.pose;
        // 10 mm of the 50 mm path is before contact: the box moves 40 mm less the resampling.
        assert!((along.x_m - 0.44).abs() < 1e-3, "{along:?}");
        assert!((along.x_m - primitive.x_m).abs() < 1e-3 && along.theta_rad.abs() < 1e-9);
    }

    #[test]
    fn bad_paths_are_errors() {
        let start = PlanarPose::new(0.4, 0.0, 0.0);
        let one = [[0.0, 0.33, 0.0]];
        assert!(logged_push(start, SIZE, 0.01, &one, 0.2).is_err());
        let back = [[0.0, 0.33, 0.0], [0.0, 0.34, 0.0]];
        assert!(logged_push(start, SIZE, 0.01, &back, 0.2).is_err());
        let nan = [[0.0, 0.33, 0.0], [0.01, f64::NAN, 0.0]];
        assert!(logged_push(start, SIZE, 0.01, &nan, 0.2).is_err());
        let ok = [[0.0, 0.33, 0.0], [0.01, 0.34, 0.0]];
        assert!(logged_push(start, SIZE, 0.0, &ok, 0.2).is_err());
    }
}
