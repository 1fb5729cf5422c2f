//! The arm's reach for the planner: [`IkReach`] answers [`Reach::reachable`] with the same
//! inverse kinematics and constraints the controller's trajectory check applies, so a push the
//! planner accepts is one the control stack will accept too (tool within its tilt cone, every
//! link above the table, joint limits, out of the base column).
//!
//! A push is reachable when the pusher centre, at push height, can
//! 1. be placed over the path's first point by a global IK solve,
//! 2. rise from there to the safe transit height (the approach, run backwards),
//! 3. follow the whole path and
//! 4. rise from its last point to the safe height (the retreat),
//!
//! Steps 2 to 4 are chains of warm-started local solves at most [`MAX_STEP_M`] apart, each
//! validated, exactly as `slp_control::check_trajectory` samples a trajectory.
//!
//! Two things keep it cheap: a ring pre-check (a path with a point well outside the measured
//! [`IkReach::ring`] is refused without any IK), and a memo of global solutions on a
//! [`MEMO_CELL_M`] grid: the first point is reached by a local solve from the solution at the
//! centre of its grid cell, and only when that fails by a global solve at the point itself.
//! Memo entries depend on the cell alone, never on which query came first, so the answer for a
//! path does not depend on the history of queries.
//!
//! # Frames
//! World frame = robot base frame, metres; the base axis is the world z axis.

use std::collections::HashMap;
use std::sync::Mutex;

use nalgebra::Vector3;
use slp_control::RobotModel;
use slp_control::ik::{IkSolver, IkTarget};
use slp_control::kinematics::Kinematics;
use slp_hal::JointVec;
use slp_planner::{Annulus, Reach};

use crate::runtime::config::StackConfig;
use crate::runtime::pushes::push_height_m;
use crate::runtime::rig::safe_height_m;

/// Largest distance between two consecutive IK samples along a path or the approach, m.
pub const MAX_STEP_M: f64 = 0.005;

/// Box height assumed for the default safe transit height, m (the tallest box `slp gen` makes).
pub const DEFAULT_BOX_HEIGHT_M: f64 = 0.06;

/// Edge of the memo's grid cells, m.
pub const MEMO_CELL_M: f64 = 0.004;

/// Local IK iterations per sample: what the controller's trajectory check allows.
const LOCAL_ITERATIONS: usize = 50;

/// How far outside the measured ring a point must be for the pre-check to refuse it without IK,
/// m. The ring is measured along a few headings only, so it is not trusted to the millimetre.
const RING_SLACK_M: f64 = 0.01;

/// Headings along which [`IkReach::new`] measures the ring: the half plane in front of the base,
/// where tables are.
pub const RING_HEADINGS_RAD: [f64; 7] = [-1.2, -0.8, -0.4, 0.0, 0.4, 0.8, 1.2];

/// Radial resolution of [`reach_ring`]'s bisection, m.
const RING_RESOLUTION_M: f64 = 2e-4;

/// The arm's reach computed with its inverse kinematics (see the module docs).
///
/// `Sync`: the memo is behind a mutex, held only to read or insert one entry.
#[derive(Debug)]
pub struct IkReach {
    ik: IkSolver,
    push_z_m: f64,
    safe_z_m: f64,
    min_z_m: f64,
    ring: Option<Annulus>,
    memo: Mutex<HashMap<(i64, i64), Option<JointVec>>>,
}

impl IkReach {
    /// The reach of the arm `model` (its pusher radius included: build it with
    /// `RobotModel::with_pusher_radius` from the scenario) with the controller's IK
    /// configuration and `seed` for the IK restarts. Push height: the push compiler's
    /// ([`push_height_m`]); safe height: the home pose's over a box of
    /// [`DEFAULT_BOX_HEIGHT_M`]. Measures the ring for the pre-check ([`reach_ring`] along
    /// [`RING_HEADINGS_RAD`]): some tens of milliseconds.
    #[must_use]
    pub fn new(model: &RobotModel, seed: u64) -> Self {
        Self::configured(model, &StackConfig::default(), seed)
    }

    /// The same with the IK and the controller's safety margin of `config` (`[ik]`,
    /// `[controller]`), as the mission's controller has them.
    #[must_use]
    pub fn configured(model: &RobotModel, config: &StackConfig, seed: u64) -> Self {
        let kin = Kinematics::new(model);
        let radius_m = kin.pusher_radius_m();
        let ik = IkSolver::new(kin, config.ik_config(seed));
        let safety = config.controller_config(None).safety;
        let mut reach = Self {
            push_z_m: push_height_m(radius_m),
            safe_z_m: safe_height_m([0.0, 0.0, DEFAULT_BOX_HEIGHT_M], radius_m),
            min_z_m: safety.table_z_m + radius_m + safety.pusher_margin_m,
            ik,
            ring: None,
            memo: Mutex::new(HashMap::new()),
        };
        reach.ring = Some(reach_ring(&reach, &RING_HEADINGS_RAD));
        reach
    }

    /// The same with other heights of the pusher centre, m: `push_z_m` during the push,
    /// `safe_z_m` in transit (the approach comes down from there). Clears the memo and measures
    /// the ring again at the new push height.
    #[must_use]
    pub fn with_heights(mut self, push_z_m: f64, safe_z_m: f64) -> Self {
        self.push_z_m = push_z_m;
        self.safe_z_m = safe_z_m;
        self.ring = None;
        self.memo = Mutex::new(HashMap::new());
        self.ring = Some(reach_ring(&self, &RING_HEADINGS_RAD));
        self
    }

    /// Pusher centre height during a push, m.
    #[must_use]
    pub fn push_z_m(&self) -> f64 {
        self.push_z_m
    }

    /// Pusher centre height in transit, m.
    #[must_use]
    pub fn safe_z_m(&self) -> f64 {
        self.safe_z_m
    }

    /// The solver (the controller's configuration with this reach's seed).
    #[must_use]
    pub fn solver(&self) -> &IkSolver {
        &self.ik
    }

    /// The ring measured at construction: distances from the base axis at which a push can
    /// start, at push height, along [`RING_HEADINGS_RAD`] (the narrowest over the headings).
    #[must_use]
    pub fn ring(&self) -> Annulus {
        self.ring.unwrap_or(Annulus {
            inner_m: 0.0,
            outer_m: f64::INFINITY,
        })
    }

    /// Whether a push can start at `p_m` (world x, y): the first point and the approach of
    /// [`Reach::reachable`] for a one-point path.
    #[must_use]
    pub fn point_reachable(&self, p_m: [f64; 2]) -> bool {
        self.reachable(&[p_m])
    }

    fn target(&self, p: [f64; 2], z: f64) -> IkTarget {
        IkTarget::at(Vector3::new(p[0], p[1], z))
    }

    /// One warm-started, validated local solve, as the controller's check does it.
    fn follow(&self, target: &IkTarget, q: &JointVec) -> Option<JointVec> {
        if target.position_m.z < self.min_z_m {
            return None;
        }
        let sol = self.ik.solve_local(target, q, LOCAL_ITERATIONS);
        self.ik.validate(target, &sol).ok().map(|()| sol.q)
    }

    /// Follows the straight segment from `a` to `b` (world points) in steps of at most
    /// [`MAX_STEP_M`], from `q` at `a`; the configuration at `b`.
    fn follow_segment(
        &self,
        a: Vector3<f64>,
        b: Vector3<f64>,
        mut q: JointVec,
    ) -> Option<JointVec> {
        let n = ((b - a).norm() / MAX_STEP_M).ceil().max(1.0) as usize;
        for k in 1..=n {
            let p = a + (b - a) * (k as f64 / n as f64);
            q = self.follow(&IkTarget::at(p), &q)?;
        }
        Some(q)
    }

    /// A valid configuration with the pusher at `p` (push height): from the memo's cell
    /// solution by a local solve, else a global solve at `p`.
    fn first_configuration(&self, p: [f64; 2]) -> Option<JointVec> {
        let target = self.target(p, self.push_z_m);
        if target.position_m.z < self.min_z_m {
            return None;
        }
        let cell = (
            (p[0] / MEMO_CELL_M).floor() as i64,
            (p[1] / MEMO_CELL_M).floor() as i64,
        );
        let cached = self.memo.lock().ok().and_then(|m| m.get(&cell).copied());
        let seed = match cached {
            Some(seed) => seed,
            None => {
                let centre = [
                    (cell.0 as f64 + 0.5) * MEMO_CELL_M,
                    (cell.1 as f64 + 0.5) * MEMO_CELL_M,
                ];
                let q = self
                    .ik
                    .solve_global(&self.target(centre, self.push_z_m), None)
                    .ok()
                    .map(|s| s.q);
                if let Ok(mut m) = self.memo.lock() {
                    m.insert(cell, q);
                }
                q
            }
        };
        if let Some(q) = seed.and_then(|q| self.follow(&target, &q)) {
            return Some(q);
        }
        let sol = self.ik.solve_global(&target, None).ok()?;
        self.ik.validate(&target, &sol).ok().map(|()| sol.q)
    }

    /// The full check, without the ring pre-check.
    fn reachable_by_ik(&self, path_m: &[[f64; 2]]) -> bool {
        let Some(&first) = path_m.first() else {
            return true;
        };
        let Some(q0) = self.first_configuration(first) else {
            return false;
        };
        let at = |p: [f64; 2], z: f64| Vector3::new(p[0], p[1], z);
        // The approach: down from the safe height to the first point, checked upwards.
        if self
            .follow_segment(at(first, self.push_z_m), at(first, self.safe_z_m), q0)
            .is_none()
        {
            return false;
        }
        let mut q = q0;
        for w in path_m.windows(2) {
            match self.follow_segment(at(w[0], self.push_z_m), at(w[1], self.push_z_m), q) {
                Some(next) => q = next,
                None => return false,
            }
        }
        // The retreat: up from the last point to the safe height.
        path_m.len() < 2 || {
            let last = path_m[path_m.len() - 1];
            self.follow_segment(at(last, self.push_z_m), at(last, self.safe_z_m), q)
                .is_some()
        }
    }
}

impl Reach for IkReach {
    /// Whether the pusher centre can follow `path_m` at push height after an approach from the
    /// safe height above its first point, and retreat to it above its last point. An empty path is reachable; a path with a non-finite
    /// point is not.
    fn reachable(&self, path_m: &[[f64; 2]]) -> bool {
        if path_m.iter().flatten().any(|v| !v.is_finite()) {
            return false;
        }
        if let Some(ring) = self.ring {
            let outside = path_m.iter().any(|p| {
                let r = p[0].hypot(p[1]);
                r < ring.inner_m - RING_SLACK_M || r > ring.outer_m + RING_SLACK_M
            });
            if outside {
                return false;
            }
        }
        self.reachable_by_ik(path_m)
    }
}

/// The ring of distances from the base axis at which a push can start (pusher centre at
/// `reach`'s push height, approach from its safe height: [`IkReach::point_reachable`] without
/// the pre-check), measured by bisection along each of `headings_rad` (world yaw, 0 = straight
/// ahead) to 0.2 mm; the narrowest ring over the headings (largest inner, smallest outer
/// radius). Starts from 0.45 m, which must be reachable along every heading; a heading where it
/// is not gives an empty ring (`inner_m > outer_m`) there and so overall.
///
/// Costs some tens of IK solves per heading.
#[must_use]
pub fn reach_ring(reach: &IkReach, headings_rad: &[f64]) -> Annulus {
    const MID_M: f64 = 0.45;
    const FAR_M: f64 = 1.5;
    let mut ring = Annulus {
        inner_m: 0.0,
        outer_m: f64::INFINITY,
    };
    for &h in headings_rad {
        let (s, c) = h.sin_cos();
        let ok = |r: f64| reach.reachable_by_ik(&[[r * c, r * s]]);
        if !ok(MID_M) {
            return Annulus {
                inner_m: MID_M,
                outer_m: 0.0,
            };
        }
        // Inner: 0 is inside the base column.
        let (mut lo, mut hi) = (0.0, MID_M);
        while hi - lo > RING_RESOLUTION_M {
            let m = 0.5 * (lo + hi);
            if ok(m) { hi = m } else { lo = m }
        }
        ring.inner_m = ring.inner_m.max(hi);
        let (mut lo, mut hi) = (MID_M, FAR_M);
        while hi - lo > RING_RESOLUTION_M {
            let m = 0.5 * (lo + hi);
            if ok(m) { lo = m } else { hi = m }
        }
        ring.outer_m = ring.outer_m.min(lo);
    }
    ring
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reach() -> IkReach {
        let model = RobotModel::lwa3()
            .unwrap()
            .with_pusher_radius(0.015)
            .unwrap();
        IkReach::new(&model, 7)
    }

    #[test]
    fn near_far_and_in_front() {
        let r = reach();
        assert!(r.reachable(&[[0.45, 0.0]]));
        assert!(r.reachable(&[[0.45, 0.0], [0.50, 0.03]]));
        assert!(!r.reachable(&[[1.0, 0.0]]));
        assert!(!r.reachable(&[[0.05, 0.0]]));
        assert!(!r.reachable(&[[0.45, 0.0], [1.0, 0.0]]));
        assert!(!r.reachable(&[[f64::NAN, 0.0]]));
        let ring = r.ring();
        assert!(ring.inner_m > 0.05 && ring.inner_m < 0.45, "{ring:?}");
        assert!(ring.outer_m > 0.45 && ring.outer_m < 1.0, "{ring:?}");
    }

    #[test]
    fn memo_does_not_change_answers() {
        let r = reach();
        let fresh = reach();
        let paths = [
            vec![[0.30, 0.10], [0.36, 0.12]],
            vec![[0.301, 0.101], [0.33, 0.05]],
            vec![[0.60, -0.20], [0.65, -0.25]],
        ];
        for p in &paths {
            r.reachable(p);
        }
        for p in paths.iter().rev() {
            assert_eq!(r.reachable(p), fresh.reachable(p), "{p:?}");
        }
    }
}
