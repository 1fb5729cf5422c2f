//! The push-to-trajectory compiler: how a planned push (a pusher path on the table with its
//! duration and speed) becomes the timed Cartesian waypoints the control node runs, and the
//! pusher track a learner predicts along. The mission, `slp learn` and `slp track` all compile
//! their pushes here, so the approach, the contact and the retreat are the same everywhere.
//!
//! A push: up to the safe height when lower, across to a point [`PRE_CONTACT_M`] behind the
//! path's first point, down to push height, the gap closed at the push speed, the path on the
//! push's own clock, a hold of [`HOLD_AT_END_S`], [`PRE_CONTACT_M`] back along the path's last
//! direction, up to the safe height. Each straight segment is timed for PCHIP, which starts and
//! stops it at rest: 1.5 times the constant-speed time, at least 0.2 s.
//!
//! The pusher leaves the face before it rises: lifted while it still presses, it rides up the
//! face and over the box's top edge, its friction dragging the face up and the edge loaded
//! downward, and a box can be carried back or tipped by it.

use slp_hal::{CartesianWaypoint, PlanarPose};

/// Transit speed of the pusher between pushes, m/s.
pub const TRANSIT_SPEED_M_S: f64 = 0.15;
/// Vertical speed (descend, retreat), m/s.
pub const VERTICAL_SPEED_M_S: f64 = 0.10;
/// The pusher starts this far behind the face, so it never lands on the box, and backs off
/// this far before it rises, m.
pub const PRE_CONTACT_M: f64 = 0.006;
/// The pusher holds at the path's end this long before it backs off, s.
pub const HOLD_AT_END_S: f64 = 0.2;
/// Pusher centre above the table during a push: its radius plus this, m.
pub const PUSH_ABOVE_RADIUS_M: f64 = 0.005;
/// Samples of the pusher path sent per push (a trajectory holds 64 waypoints).
pub const PATH_SAMPLES: usize = 24;
/// Sample period of a commanded pusher track, s.
pub const TRACK_DT_S: f64 = 0.01;
/// Shortest time to close the pre-contact gap, s.
const MIN_GAP_S: f64 = 0.05;
/// Segments shorter than this are left out, m.
const MIN_SEGMENT_M: f64 = 1e-4;
/// Shortest time of a straight segment, s.
const MIN_SEGMENT_S: f64 = 0.2;

/// Speeds and distances of the scripted push of `slp track` (one edge, pushed 5 cm).
mod scripted {
    /// Transit speed, m/s.
    pub const TRANSIT_SPEED_M_S: f64 = 0.10;
    /// Descend and retreat speed, m/s.
    pub const DESCEND_SPEED_M_S: f64 = 0.05;
    /// Push speed, m/s.
    pub const PUSH_SPEED_M_S: f64 = 0.03;
    /// How far before the contact the pusher comes down, m.
    pub const APPROACH_GAP_M: f64 = 0.03;
    /// How far past the contact it pushes, m.
    pub const PUSH_PAST_CONTACT_M: f64 = 0.05;
}

/// Pusher centre height during a push with a pusher of `radius_m`, m.
#[must_use]
pub fn push_height_m(radius_m: f64) -> f64 {
    radius_m + PUSH_ABOVE_RADIUS_M
}

/// The highest box-table friction the mission guards against tipping for.
pub const TIPPING_FRICTION_BOUND: f64 = 0.9;

/// Where the leading edge of a box's supports is taken to lie, as a fraction of its half depth
/// along the push: a box does not bear on its very edges (a warped or soft bottom, rounded
/// edges), so it tips before its geometry says. (The simulator's default support grid, 4 x 4
/// at the cells' centres, has its front row exactly there.)
pub const TIPPING_SUPPORT_FRACTION: f64 = 0.75;

/// The least depth along a push of a box pushed at height `push_z_m` that does not tip at
/// [`TIPPING_FRICTION_BOUND`] with its supports' edge at [`TIPPING_SUPPORT_FRACTION`] of its
/// half depth, m: a box slides under `mu m g` against a force at height `z_p`, which tips it
/// over its leading edge when `mu z_p` exceeds that edge's distance from its centre
/// (`slp_planner::shallow_face`). 4.8 cm for the 15 mm pusher.
#[must_use]
pub fn tipping_depth_m(push_z_m: f64) -> f64 {
    2.0 * TIPPING_FRICTION_BOUND * push_z_m / TIPPING_SUPPORT_FRACTION
}

/// Why a push cannot be compiled.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum PushError {
    /// Fewer than two path points.
    #[error("a push path needs at least two points")]
    ShortPath,
    /// The first two points coincide (or are not finite).
    #[error("the push path does not move")]
    NoDirection,
    /// No speed or no duration.
    #[error("a push with no speed")]
    NoSpeed,
}

/// A waypoint with the tool's yaw.
#[must_use]
pub fn waypoint(p: [f64; 3], yaw_rad: f64, t_s: f64) -> CartesianWaypoint {
    CartesianWaypoint {
        x_m: p[0],
        y_m: p[1],
        z_m: p[2],
        yaw_rad,
        t_s,
    }
}

/// Timed waypoints built segment by segment from a start.
#[derive(Debug, Clone)]
pub struct Segments {
    wps: Vec<CartesianWaypoint>,
}

impl Segments {
    /// Starts at `p` at time 0 with the tool at `yaw_rad`.
    #[must_use]
    pub fn from(p: [f64; 3], yaw_rad: f64) -> Self {
        Self {
            wps: vec![waypoint(p, yaw_rad, 0.0)],
        }
    }

    fn last(&self) -> CartesianWaypoint {
        // Never empty: `from` puts the first waypoint in.
        self.wps[self.wps.len() - 1]
    }

    /// Appends a straight segment to `p` at `speed_m_s` (none when `p` is where the last one
    /// ends).
    pub fn go(&mut self, p: [f64; 3], speed_m_s: f64) {
        let last = self.last();
        let d = ((p[0] - last.x_m).powi(2) + (p[1] - last.y_m).powi(2) + (p[2] - last.z_m).powi(2))
            .sqrt();
        if d < MIN_SEGMENT_M {
            return;
        }
        self.wps.push(waypoint(
            p,
            last.yaw_rad,
            last.t_s + (1.5 * d / speed_m_s).max(MIN_SEGMENT_S),
        ));
    }

    /// Appends `p` at time `t_s`.
    pub fn at(&mut self, p: [f64; 3], t_s: f64) {
        let yaw = self.last().yaw_rad;
        self.wps.push(waypoint(p, yaw, t_s));
    }

    /// The time of the last waypoint, s.
    #[must_use]
    pub fn end_s(&self) -> f64 {
        self.last().t_s
    }

    /// Waypoints so far.
    #[must_use]
    pub fn len(&self) -> usize {
        self.wps.len()
    }

    /// Never: there is always the start.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.wps.is_empty()
    }

    /// The waypoints.
    #[must_use]
    pub fn into_waypoints(self) -> Vec<CartesianWaypoint> {
        self.wps
    }
}

/// The moves between pushes: up to the safe height `safe_z_m` when lower, one straight line
/// that stays above it, down to `to`. A move to where the pusher already is still moves (1 mm
/// up), so a trajectory always has two waypoints.
#[must_use]
pub fn transfer(
    from: [f64; 3],
    yaw_rad: f64,
    to: [f64; 3],
    safe_z_m: f64,
) -> Vec<CartesianWaypoint> {
    let mut s = Segments::from(from, yaw_rad);
    s.go(
        [from[0], from[1], safe_z_m.max(from[2])],
        VERTICAL_SPEED_M_S,
    );
    s.go([to[0], to[1], safe_z_m.max(to[2])], TRANSIT_SPEED_M_S);
    s.go(to, VERTICAL_SPEED_M_S);
    if s.len() == 1 {
        s.go([to[0], to[1], to[2] + 1e-3], VERTICAL_SPEED_M_S);
    }
    s.into_waypoints()
}

/// A planned push on the table: the pusher centre's path, sampled evenly in time over
/// `duration_s`, and the pusher's speed.
#[derive(Debug, Clone, Copy)]
pub struct PlannedPush<'a> {
    /// Pusher centre, world, m; at least two points.
    pub path_m: &'a [[f64; 2]],
    /// Duration of the path, s.
    pub duration_s: f64,
    /// Pusher speed, m/s (the gap before contact is closed at it).
    pub speed_m_s: f64,
}

impl PlannedPush<'_> {
    /// The path's first point and its unit direction there.
    fn start(&self) -> Result<([f64; 2], [f64; 2]), PushError> {
        let (Some(first), Some(second)) = (self.path_m.first(), self.path_m.get(1)) else {
            return Err(PushError::ShortPath);
        };
        let dx = second[0] - first[0];
        let dy = second[1] - first[1];
        let d = dx.hypot(dy);
        if !(d.is_finite() && d > 0.0) {
            return Err(PushError::NoDirection);
        }
        if !(self.speed_m_s > 0.0 && self.duration_s > 0.0) {
            return Err(PushError::NoSpeed);
        }
        Ok((*first, [dx / d, dy / d]))
    }

    /// Where the pusher comes down: [`PRE_CONTACT_M`] behind the first point.
    fn pre_contact(first: [f64; 2], path: &[[f64; 2]]) -> [f64; 2] {
        let dx = path[1][0] - first[0];
        let dy = path[1][1] - first[1];
        let d = dx.hypot(dy);
        [
            first[0] - PRE_CONTACT_M * dx / d,
            first[1] - PRE_CONTACT_M * dy / d,
        ]
    }

    /// Time to close the pre-contact gap at the push speed, s.
    fn gap_s(&self) -> f64 {
        (PRE_CONTACT_M / self.speed_m_s).max(MIN_GAP_S)
    }
}

/// A push compiled for the arm.
#[derive(Debug, Clone)]
pub struct CompiledPush {
    /// The trajectory from the pusher's position to the retreat above the path's end.
    pub waypoints: Vec<CartesianWaypoint>,
    /// The push direction at contact (unit, world).
    pub dir: [f64; 2],
    /// When the pusher is at the pre-contact point at push height, s.
    pub t_pre_s: f64,
    /// When it reaches the path's first point (contact), s.
    pub t_contact_s: f64,
}

/// Compiles `push` from the pusher at `from` (tool yaw `yaw_rad`): at push height `push_z_m`,
/// transit at `safe_z_m`. At most [`PATH_SAMPLES`] path points go into the trajectory (evenly
/// strided, the last always).
///
/// # Errors
/// [`PushError`] for a path of fewer than two points, one that does not move, or no speed.
pub fn compile_push(
    from: [f64; 3],
    yaw_rad: f64,
    push_z_m: f64,
    safe_z_m: f64,
    push: &PlannedPush<'_>,
) -> Result<CompiledPush, PushError> {
    let (first, dir) = push.start()?;
    let path = push.path_m;
    let pre = PlannedPush::pre_contact(first, path);
    let mut s = Segments::from(from, yaw_rad);
    s.go(
        [from[0], from[1], safe_z_m.max(from[2])],
        VERTICAL_SPEED_M_S,
    );
    s.go([pre[0], pre[1], safe_z_m], TRANSIT_SPEED_M_S);
    s.go([pre[0], pre[1], push_z_m], VERTICAL_SPEED_M_S);
    // Close the gap at the push speed, then the path on the push's own clock.
    let gap_s = push.gap_s();
    let t_contact = s.end_s() + gap_s;
    s.at([first[0], first[1], push_z_m], t_contact);
    let n = path.len();
    let stride = (n.saturating_sub(1)).div_ceil(PATH_SAMPLES).max(1);
    let mut k = stride;
    while k < n {
        let p = path[k];
        let t = t_contact + push.duration_s * k as f64 / (n - 1) as f64;
        s.at([p[0], p[1], push_z_m], t);
        if k == n - 1 {
            break;
        }
        k = (k + stride).min(n - 1);
    }
    let last = path[n - 1];
    let end_s = s.end_s();
    s.at([last[0], last[1], push_z_m], end_s + HOLD_AT_END_S);
    let away = last_direction(path).unwrap_or(dir);
    let off = [
        last[0] - PRE_CONTACT_M * away[0],
        last[1] - PRE_CONTACT_M * away[1],
    ];
    s.go([off[0], off[1], push_z_m], VERTICAL_SPEED_M_S);
    s.go([off[0], off[1], safe_z_m], VERTICAL_SPEED_M_S);
    Ok(CompiledPush {
        waypoints: s.into_waypoints(),
        dir,
        t_pre_s: t_contact - gap_s,
        t_contact_s: t_contact,
    })
}

/// The unit direction of the last step of `path` that moves, if one does.
fn last_direction(path: &[[f64; 2]]) -> Option<[f64; 2]> {
    path.windows(2).rev().find_map(|w| {
        let (dx, dy) = (w[1][0] - w[0][0], w[1][1] - w[0][1]);
        let d = dx.hypot(dy);
        (d.is_finite() && d > MIN_SEGMENT_M).then(|| [dx / d, dy / d])
    })
}

/// The pusher's commanded track of `push` on the table, every [`TRACK_DT_S`]: the approach from
/// [`PRE_CONTACT_M`] behind the path at the push speed, then the path on the push's clock
/// (linear between its points), as [`compile_push`] commands it.
///
/// # Errors
/// As [`compile_push`].
pub fn commanded_track(push: &PlannedPush<'_>) -> Result<Vec<[f64; 2]>, PushError> {
    let (first, _) = push.start()?;
    let path = push.path_m;
    let pre = PlannedPush::pre_contact(first, path);
    let t_gap = push.gap_s();
    let n = path.len();
    let steps = ((t_gap + push.duration_s) / TRACK_DT_S).round() as usize;
    let at = |t: f64| -> [f64; 2] {
        if t < t_gap {
            let k = t / t_gap;
            [
                pre[0] + k * (first[0] - pre[0]),
                pre[1] + k * (first[1] - pre[1]),
            ]
        } else {
            let s = ((t - t_gap) / push.duration_s).min(1.0) * (n - 1) as f64;
            let i = (s.floor() as usize).min(n - 2);
            let f = s - i as f64;
            [
                path[i][0] + f * (path[i + 1][0] - path[i][0]),
                path[i][1] + f * (path[i + 1][1] - path[i][1]),
            ]
        }
    };
    Ok((0..=steps).map(|k| at(k as f64 * TRACK_DT_S)).collect())
}

/// The scripted push of one box edge (`slp track`), as waypoints from the pusher at `from`:
/// approach at `safe_z_m` to [`scripted::APPROACH_GAP_M`] before the contact with the middle of
/// the edge, descend to push height, push [`scripted::PUSH_PAST_CONTACT_M`] past the contact,
/// back off [`PRE_CONTACT_M`] and rise. `edge_dir_body` is the push direction in the box's body axes (a unit axis).
#[must_use]
pub fn scripted_push(
    from: [f64; 3],
    yaw_rad: f64,
    pose: &PlanarPose,
    size_m: [f64; 3],
    radius_m: f64,
    safe_z_m: f64,
    edge_dir_body: [f64; 2],
) -> Vec<CartesianWaypoint> {
    let half = if edge_dir_body[0] != 0.0 {
        size_m[0] / 2.0
    } else {
        size_m[1] / 2.0
    };
    let (s, c) = pose.theta_rad.sin_cos();
    let dir = [
        c * edge_dir_body[0] - s * edge_dir_body[1],
        s * edge_dir_body[0] + c * edge_dir_body[1],
    ];
    // Pusher centre touching the edge's midpoint.
    let contact_body = [
        -edge_dir_body[0] * (half + radius_m),
        -edge_dir_body[1] * (half + radius_m),
    ];
    let contact = pose.transform_point(contact_body);
    let along = |d: f64| [contact[0] + d * dir[0], contact[1] + d * dir[1]];
    let pre = along(-scripted::APPROACH_GAP_M);
    let end = along(scripted::PUSH_PAST_CONTACT_M);
    let z_push = push_height_m(radius_m);
    let mut s = Segments::from(from, yaw_rad);
    s.go([pre[0], pre[1], safe_z_m], scripted::TRANSIT_SPEED_M_S);
    s.go([pre[0], pre[1], z_push], scripted::DESCEND_SPEED_M_S);
    s.go([end[0], end[1], z_push], scripted::PUSH_SPEED_M_S);
    let off = along(scripted::PUSH_PAST_CONTACT_M - PRE_CONTACT_M);
    s.go([off[0], off[1], z_push], scripted::DESCEND_SPEED_M_S);
    s.go([off[0], off[1], safe_z_m], scripted::DESCEND_SPEED_M_S);
    s.into_waypoints()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn straight(n: usize) -> Vec<[f64; 2]> {
        (0..n).map(|k| [0.4 + 0.002 * k as f64, 0.1]).collect()
    }

    #[test]
    fn a_compiled_push_comes_down_behind_the_path_and_runs_it_on_its_clock() {
        let path = straight(51);
        let push = PlannedPush {
            path_m: &path,
            duration_s: 4.0,
            speed_m_s: 0.025,
        };
        let c = compile_push([0.3, 0.0, 0.2], 0.1, 0.02, 0.15, &push).unwrap();
        let w = &c.waypoints;
        // Up (already above: none), across at the safe height, down behind the first point.
        assert_eq!(w[1].z_m, 0.15);
        assert!((w[1].x_m - (0.4 - PRE_CONTACT_M)).abs() < 1e-12);
        assert_eq!(w[2].z_m, 0.02);
        assert!((c.t_contact_s - c.t_pre_s - PRE_CONTACT_M / 0.025).abs() < 1e-12);
        // The path's last point at the contact time plus the duration, held, then backed off
        // the face at push height before the retreat up.
        let end = w[w.len() - 4];
        assert!((end.x_m - 0.5).abs() < 1e-12 && (end.t_s - (c.t_contact_s + 4.0)).abs() < 1e-12);
        let held = w[w.len() - 3];
        assert!(held.x_m == end.x_m && (held.t_s - end.t_s - HOLD_AT_END_S).abs() < 1e-12);
        let off = w[w.len() - 2];
        assert!((off.x_m - (0.5 - PRE_CONTACT_M)).abs() < 1e-12 && off.z_m == 0.02);
        let up = w[w.len() - 1];
        assert!(up.x_m == off.x_m && up.y_m == off.y_m && up.z_m == 0.15);
        // At most PATH_SAMPLES path points besides the contact.
        let on_path = w.iter().filter(|p| p.z_m == 0.02).count();
        assert!(on_path <= PATH_SAMPLES + 2, "{on_path}");
        assert!(w.windows(2).all(|p| p[1].t_s > p[0].t_s));
        assert!(w.iter().all(|p| p.yaw_rad == 0.1));
    }

    #[test]
    fn the_pusher_backs_off_along_the_paths_last_direction_before_it_rises() {
        // Along x, then along y, then standing still at the end.
        let mut path: Vec<[f64; 2]> = (0..5).map(|k| [0.4 + 0.002 * k as f64, 0.1]).collect();
        path.extend((1..5).map(|k| [0.408, 0.1 + 0.002 * k as f64]));
        path.push([0.408, 0.108]);
        let push = PlannedPush {
            path_m: &path,
            duration_s: 1.0,
            speed_m_s: 0.02,
        };
        let w = compile_push([0.3, 0.0, 0.2], 0.0, 0.02, 0.15, &push)
            .unwrap()
            .waypoints;
        let off = w[w.len() - 2];
        assert!((off.x_m - 0.408).abs() < 1e-12, "{off:?}");
        assert!((off.y_m - (0.108 - PRE_CONTACT_M)).abs() < 1e-12, "{off:?}");
        assert_eq!(off.z_m, 0.02);
    }

    #[test]
    fn the_commanded_track_matches_the_compiled_push_at_contact_and_end() {
        let path = straight(11);
        let push = PlannedPush {
            path_m: &path,
            duration_s: 1.0,
            speed_m_s: 0.02,
        };
        let track = commanded_track(&push).unwrap();
        let gap = PRE_CONTACT_M / 0.02;
        assert_eq!(track.len(), ((gap + 1.0) / TRACK_DT_S).round() as usize + 1);
        assert!((track[0][0] - (0.4 - PRE_CONTACT_M)).abs() < 1e-12);
        let last = track[track.len() - 1];
        assert!((last[0] - 0.42).abs() < 1e-12 && (last[1] - 0.1).abs() < 1e-12);
    }

    #[test]
    fn degenerate_pushes_are_refused_with_what_is_wrong() {
        let one = [[0.4, 0.1]];
        let still = [[0.4, 0.1], [0.4, 0.1]];
        let path = straight(3);
        let cases: [(&[[f64; 2]], f64, PushError); 3] = [
            (&one, 0.02, PushError::ShortPath),
            (&still, 0.02, PushError::NoDirection),
            (&path, 0.0, PushError::NoSpeed),
        ];
        for (p, speed, want) in cases {
            let push = PlannedPush {
                path_m: p,
                duration_s: 1.0,
                speed_m_s: speed,
            };
            assert_eq!(
                compile_push([0.3, 0.0, 0.2], 0.0, 0.02, 0.15, &push).unwrap_err(),
                want
            );
            assert_eq!(commanded_track(&push).unwrap_err(), want);
        }
        assert_eq!(
            PushError::NoDirection.to_string(),
            "the push path does not move"
        );
    }

    #[test]
    fn a_transfer_to_where_the_pusher_is_still_moves() {
        let w = transfer([0.3, 0.0, 0.2], 0.0, [0.3, 0.0, 0.2], 0.1);
        assert_eq!(w.len(), 2);
        assert!((w[1].z_m - 0.201).abs() < 1e-12);
    }
}
