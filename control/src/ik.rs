//! Inverse kinematics for the pusher centre: a 3-DOF position task on a 7-joint arm.
//!
//! The sphere needs only its centre placed, so four degrees of freedom are redundancy. They are
//! spent in the null space of the position Jacobian, `dq = J# e + (I - J# J) z` with `z` the
//! negative gradient of a secondary cost: tool tilt (point down as far as the position allows),
//! joint-limit avoidance, every link above the table, and a weak tool-yaw preference.
//!
//! [`IkSolver::solve_local`] is the real-time tracker (warm-started, a few iterations per control
//! tick); [`IkSolver::solve_global`] is the cold start (structured and seeded random restarts, the
//! best valid solution wins); [`IkSolver::validate`] is the one place the hard constraints are
//! checked.

use core::f64::consts::PI;

use nalgebra::{Matrix2, Matrix3, SMatrix, Vector2, Vector3};
use slp_hal::math::{SplitMix64, wrap_angle};
use slp_hal::{JointVec, N_JOINTS};

use crate::kinematics::{Chain, Kinematics, Matrix3x7, lowest_of, tilt_of};

/// A target for the pusher centre.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IkTarget {
    /// Sphere centre, world frame, m.
    pub position_m: Vector3<f64>,
    /// Preferred tool yaw (heading of the tool x axis on the table), radians. A weak preference
    /// only: it never costs position accuracy or tilt.
    pub yaw_rad: Option<f64>,
}

impl IkTarget {
    /// A position target without a yaw preference.
    #[must_use]
    pub fn at(position_m: Vector3<f64>) -> Self {
        Self {
            position_m,
            yaw_rad: None,
        }
    }

    fn is_finite(&self) -> bool {
        self.position_m.iter().all(|v| v.is_finite()) && self.yaw_rad.is_none_or(f64::is_finite)
    }
}

/// Constraints, tolerances and gains of the solver.
#[derive(Clone, Copy, Debug)]
pub struct IkConfig {
    /// Largest allowed angle between the tool z axis and world -z, rad.
    pub tilt_cone_rad: f64,
    /// Height of the table top in the world frame, m.
    pub table_z_m: f64,
    /// Every joint origin from joint 2 on, the flange and the stem stay this far above the table, m.
    pub link_clearance_m: f64,
    /// Radius of the base column, m: a pusher centre closer than this plus the sphere radius to the
    /// base axis, below joint 1, is inside it. The URDF's base has no collision shape, so this is
    /// configuration.
    pub base_column_radius_m: f64,
    /// A solution is converged when the pusher centre is this close to the target, m.
    pub tolerance_m: f64,
    /// Damping of the least-squares step near singularities, m. Applied in proportion to how close
    /// the position Jacobian is to singular (see `manipulability_threshold`), so away from
    /// singularities the step is the exact pseudo-inverse one.
    pub damping: f64,
    /// Manipulability `sqrt(det(J J^T))` (m^3) below which damping fades in.
    pub manipulability_threshold: f64,
    /// Iterations per start in [`IkSolver::solve_global`].
    pub max_iterations: usize,
    /// Seeded random restarts in [`IkSolver::solve_global`], used when the structured starts find
    /// no valid solution.
    pub restarts: usize,
    /// Seed of the restarts' random generator (the same seed gives the same solutions).
    pub seed: u64,
    /// Largest joint step of the task part per iteration (2-norm), rad.
    pub max_step_rad: f64,
    /// Null-space gain in [`IkSolver::solve_local`] (step = gain * -gradient, projected).
    pub local_null_gain: f64,
    /// Largest null-space step per iteration in [`IkSolver::solve_local`] (2-norm), rad. Bounds
    /// how fast the redundancy drifts (at 1 kHz, 1e-3 rad is 1 rad/s) and the second-order
    /// position error it introduces.
    pub local_null_step_rad: f64,
    /// Null-space gain in [`IkSolver::solve_global`].
    pub global_null_gain: f64,
    /// Largest null-space step per iteration in [`IkSolver::solve_global`], rad.
    pub global_null_step_rad: f64,
    /// Weight of the tilt cost `1 - cos(tilt)` in the null-space gradient.
    pub tilt_weight: f64,
    /// Fraction of the tool axis' horizontal part the prioritised tilt task removes per
    /// iteration (0 disables the task and leaves tilt to the gradient alone).
    pub tilt_task_gain: f64,
    /// Damping of the tilt task's pseudo-inverse (dimensionless): where the position leaves no
    /// freedom to tilt, the task fades instead of blowing up.
    pub tilt_task_damping: f64,
    /// Weight of the joint-limit cost `sum (margin - distance to limit)^2` inside the margin.
    pub limit_weight: f64,
    /// Joints closer than this to a limit are pushed away, rad.
    pub limit_margin_rad: f64,
    /// Weight of the table cost `sum (h - z)^2` over the checked points below `h = table +
    /// clearance + table_margin_m`, 1/m^2.
    pub table_weight: f64,
    /// How far above the hard clearance the table cost starts, m.
    pub table_margin_m: f64,
    /// Weight of the yaw preference `1 - cos(yaw - yaw_target)`.
    pub yaw_weight: f64,
}

impl Default for IkConfig {
    fn default() -> Self {
        Self {
            tilt_cone_rad: 45f64.to_radians(),
            table_z_m: 0.0,
            link_clearance_m: 0.03,
            base_column_radius_m: 0.08,
            tolerance_m: 1e-5,
            damping: 0.01,
            manipulability_threshold: 0.005,
            max_iterations: 100,
            restarts: 8,
            seed: 0x5EED_1A3A_u64,
            max_step_rad: 0.3,
            local_null_gain: 0.05,
            local_null_step_rad: 1e-3,
            global_null_gain: 0.5,
            global_null_step_rad: 0.1,
            tilt_weight: 1.0,
            tilt_task_gain: 0.5,
            tilt_task_damping: 0.05,
            limit_weight: 2.0,
            limit_margin_rad: 0.2,
            table_weight: 50.0,
            table_margin_m: 0.02,
            yaw_weight: 0.05,
        }
    }
}

/// A joint position for a target, with how well it meets it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IkSolution {
    /// Joint position, within the joint limits.
    pub q: JointVec,
    /// Distance of the pusher centre from the target, m (infinite for a non-finite target).
    pub position_error_m: f64,
    /// Tool tilt from straight down, rad.
    pub tilt_rad: f64,
    /// Iterations taken (for a global solve: by the start that won).
    pub iterations: usize,
    /// `position_error_m <= tolerance_m`.
    pub converged: bool,
}

/// Why IK failed. `Copy`, no heap: safe to return from the control loop.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum IkError {
    /// No valid solution was found. `reason` names the constraint that failed for the best
    /// candidate: "out of reach", "tilt outside the cone", "link below the table", "joint
    /// limits", "pusher below the table", "inside the base column".
    #[error(
        "target ({:.4}, {:.4}, {:.4}) m unreachable: {reason} (best position error {best_error_m:.3e} m)",
        target_m[0], target_m[1], target_m[2]
    )]
    Unreachable {
        /// The target, world frame, m.
        target_m: [f64; 3],
        /// The smallest position error any start reached, m.
        best_error_m: f64,
        /// The failed constraint.
        reason: &'static str,
    },
    /// The target, the seed or the solution contains NaN or infinity.
    #[error("IK input or solution is not finite")]
    NotFinite,
    /// [`IkSolver::validate`]: a solution violates a constraint.
    #[error("IK solution violates {constraint}: {value:.4e} against the limit {limit:.4e}")]
    Violated {
        /// The constraint (the same names as `Unreachable::reason`; "position error" for a
        /// solution that misses its target).
        constraint: &'static str,
        /// The solution's value (rad or m).
        value: f64,
        /// The bound it broke.
        limit: f64,
    },
}

const OUT_OF_REACH: &str = "out of reach";
const TILT: &str = "tilt outside the cone";
const LINK_BELOW_TABLE: &str = "link below the table";
const JOINT_LIMITS: &str = "joint limits";
const PUSHER_BELOW_TABLE: &str = "pusher below the table";
const BASE_COLUMN: &str = "inside the base column";

/// The shoulder-elbow-wrist plane of the arm with joints 3 and 5 at zero, used for analytic
/// starting points of the global solve. Built from the model and checked against FK in
/// [`PlanarSeeds::from_kinematics`]; absent for a model that does not have this structure.
#[derive(Clone, Copy, Debug)]
struct PlanarSeeds {
    shoulder_z_m: f64,
    upper_m: f64,
    fore_m: f64,
    hand_m: f64,
}

impl PlanarSeeds {
    fn from_kinematics(kin: &Kinematics) -> Option<Self> {
        let c = kin.chain(&JointVec::zeros());
        let seeds = Self {
            shoulder_z_m: c.origin[1].z,
            upper_m: (c.origin[3] - c.origin[1]).norm(),
            fore_m: (c.origin[5] - c.origin[3]).norm(),
            hand_m: (c.pusher - c.origin[5]).norm(),
        };
        // The planar model assumes a vertical zero pose through the base axis and joints 2, 4, 6
        // pitching the same way: check it on a bent pose instead of trusting it.
        let q = JointVec::from_column_slice(&[0.7, 0.4, 0.0, 0.9, 0.0, -0.6, 0.3]);
        let p = kin.pusher_position(&q);
        let (t1, t2, t3) = (q[1], q[1] + q[3], q[1] + q[3] + q[5]);
        let r = seeds.upper_m * t1.sin() + seeds.fore_m * t2.sin() + seeds.hand_m * t3.sin();
        let z = seeds.shoulder_z_m
            + seeds.upper_m * t1.cos()
            + seeds.fore_m * t2.cos()
            + seeds.hand_m * t3.cos();
        let planar = Vector3::new(r * q[0].cos(), r * q[0].sin(), z);
        let axis_ok = c.origin[1].xy().norm() < 1e-9 && c.pusher.xy().norm() < 1e-9;
        (axis_ok && (planar - p).norm() < 1e-9).then_some(seeds)
    }

    /// The planar solution with the tool leaning `lean_rad` from straight down (positive: tip
    /// away from the base), elbow sign `elbow`, reaching over the front (`back = false`) or over
    /// the back of the base. `None` when out of reach of the plane.
    fn solve(&self, p: &Vector3<f64>, lean_rad: f64, elbow: f64, back: bool) -> Option<JointVec> {
        let mut phi = p.y.atan2(p.x);
        let mut r = p.xy().norm();
        if back {
            phi = wrap_angle(phi + PI);
            r = -r;
        }
        // Direction of the tool z from vertical, in the plane: pi is straight down. Both lean
        // signs are tried by the caller, so which one is "outward" does not matter here.
        let t3 = PI - lean_rad;
        let wr = r - self.hand_m * t3.sin();
        let wz = p.z - self.hand_m * t3.cos() - self.shoulder_z_m;
        let d2 = wr * wr + wz * wz;
        let c4 =
            (d2 - self.upper_m.powi(2) - self.fore_m.powi(2)) / (2.0 * self.upper_m * self.fore_m);
        if !(-1.0..=1.0).contains(&c4) {
            return None;
        }
        let q4 = elbow * c4.acos();
        let q2 =
            wr.atan2(wz) - (self.fore_m * q4.sin()).atan2(self.upper_m + self.fore_m * q4.cos());
        let q6 = wrap_angle(t3 - q2 - q4);
        Some(JointVec::from_column_slice(&[
            phi,
            wrap_angle(q2),
            0.0,
            q4,
            0.0,
            q6,
            0.0,
        ]))
    }
}

/// Position IK with null-space redundancy resolution for the pusher centre.
///
/// # Real-time
/// [`Self::solve_local`], [`Self::joint_velocity`] and [`Self::validate`] are allocation-free and
/// bounded; [`Self::solve_global`] is allocation-free too but runs many starts: call it off the
/// control tick (or once at start-up).
#[derive(Clone, Debug)]
pub struct IkSolver {
    kin: Kinematics,
    cfg: IkConfig,
    planar: Option<PlanarSeeds>,
}

/// Per-step options: how strongly the null space moves, and whether it moves at all.
#[derive(Clone, Copy)]
struct NullGains {
    gain: f64,
    max_step_rad: f64,
}

impl IkSolver {
    /// A solver for `kin` with `cfg`.
    #[must_use]
    pub fn new(kin: Kinematics, cfg: IkConfig) -> Self {
        let planar = PlanarSeeds::from_kinematics(&kin);
        Self { kin, cfg, planar }
    }

    /// The kinematics the solver uses.
    #[must_use]
    pub fn kinematics(&self) -> &Kinematics {
        &self.kin
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> &IkConfig {
        &self.cfg
    }

    /// Warm-started damped least squares from `q_seed`, at most `max_iters` iterations; stops as
    /// soon as the pusher centre is within `tolerance_m`. Each iteration also drifts the
    /// redundancy a bounded amount (`local_null_step_rad`) down the secondary cost, so a
    /// tracked target keeps the tool pointing down. A target that moved <= 1 mm since the seed's
    /// solution converges in 1-2 iterations.
    ///
    /// Never panics. The result is always within the joint limits (the seed is clamped; a
    /// non-finite seed entry is replaced by its joint's mid-range). A non-finite target returns
    /// the clamped seed with `position_error_m = inf` and `converged = false`.
    ///
    /// # Real-time
    /// Allocation-free, bounded by `max_iters`: about one FK plus a 3x3 inverse per iteration.
    #[must_use]
    pub fn solve_local(
        &self,
        target: &IkTarget,
        q_seed: &JointVec,
        max_iters: usize,
    ) -> IkSolution {
        let gains = NullGains {
            gain: self.cfg.local_null_gain,
            max_step_rad: self.cfg.local_null_step_rad,
        };
        let q = self.sanitize(q_seed);
        if !target.is_finite() {
            return IkSolution {
                q,
                position_error_m: f64::INFINITY,
                tilt_rad: self.kin.tool_tilt_rad(&q),
                iterations: 0,
                converged: false,
            };
        }
        let (q, c, iterations) = self.iterate(target, q, max_iters, gains, false);
        self.solution(target, q, &c, iterations)
    }

    /// Cold-start solve: runs the damped least-squares iteration with strong null-space descent
    /// from `q_hint` (if given), from analytic starts in the arm's vertical plane (several tool
    /// leans, both elbows, front and back), and, if none of those is valid, from `restarts`
    /// seeded random joint positions. Of the valid solutions (converged, tilt within the cone,
    /// links above the table + clearance, within limits) it returns the one closest to `q_hint`
    /// if given, else the one with the lowest tilt, ties broken by distance from the limits.
    ///
    /// Deterministic: the random starts come from `seed` alone.
    ///
    /// # Errors
    /// [`IkError::NotFinite`] for a non-finite target or hint; [`IkError::Unreachable`] naming the
    /// constraint that failed for the best candidate.
    ///
    /// # Real-time
    /// Allocation-free but long (tens to hundreds of microseconds): not for the control tick.
    pub fn solve_global(
        &self,
        target: &IkTarget,
        q_hint: Option<&JointVec>,
    ) -> Result<IkSolution, IkError> {
        if !target.is_finite() || q_hint.is_some_and(|h| h.iter().any(|v| !v.is_finite())) {
            return Err(IkError::NotFinite);
        }
        let p = target.position_m;
        let target_m = [p.x, p.y, p.z];
        let unreachable = |best_error_m, reason| IkError::Unreachable {
            target_m,
            best_error_m,
            reason,
        };
        // Cheap rejections first: they also give the clearest reasons.
        let radius = self.kin.pusher_radius_m();
        if p.z < self.cfg.table_z_m + radius {
            return Err(unreachable(f64::INFINITY, PUSHER_BELOW_TABLE));
        }
        if self.in_base_column(&p) {
            return Err(unreachable(f64::INFINITY, BASE_COLUMN));
        }
        let reach = (p - self.kin.base_origin_m()).norm() - self.kin.reach_bound_m();
        if reach > 0.0 {
            return Err(unreachable(reach, OUT_OF_REACH));
        }

        let gains = NullGains {
            gain: self.cfg.global_null_gain,
            max_step_rad: self.cfg.global_null_step_rad,
        };
        let mut search = Search::default();
        if let Some(h) = q_hint {
            self.try_start(target, self.sanitize(h), gains, q_hint, &mut search);
        }
        if let Some(planar) = &self.planar {
            let cone = self.cfg.tilt_cone_rad;
            for lean in [0.0, 0.5 * cone, -0.5 * cone, 0.9 * cone, -0.9 * cone] {
                for elbow in [1.0, -1.0] {
                    for back in [false, true] {
                        if let Some(mut q) = planar.solve(&p, lean, elbow, back) {
                            if let Some(yaw) = target.yaw_rad {
                                q[6] = self.q7_for_yaw(&q, yaw);
                            }
                            if self.kin.limits().contains(&q) {
                                self.try_start(target, q, gains, q_hint, &mut search);
                            }
                        }
                    }
                }
            }
        }
        if search.best.is_none() {
            let mut rng = SplitMix64::new(self.cfg.seed);
            let lim = self.kin.limits();
            for _ in 0..self.cfg.restarts {
                let q = JointVec::from_fn(|i, _| {
                    lim.pos_min_rad[i] + rng.next_f64() * (lim.pos_max_rad[i] - lim.pos_min_rad[i])
                });
                self.try_start(target, q, gains, q_hint, &mut search);
            }
        }
        match search.best {
            Some((sol, _)) => Ok(sol),
            None => Err(unreachable(
                search.best_error_m,
                search.failure.map_or(OUT_OF_REACH, |(r, _)| r),
            )),
        }
    }

    /// The joint velocity that moves the pusher centre at `v_m_s` (world frame): the damped
    /// pseudo-inverse of the position Jacobian, no null-space motion. Damping fades in only near
    /// singularities, so elsewhere `J * qd == v` to rounding.
    ///
    /// # Real-time
    /// Allocation-free: one FK, a 3x7 Jacobian and a 3x3 inverse.
    #[must_use]
    pub fn joint_velocity(&self, q: &JointVec, v_m_s: &Vector3<f64>) -> JointVec {
        let c = self.kin.chain(q);
        let j = Kinematics::position_jacobian_of(&c);
        let Some(a) = self.damped_inverse(&j) else {
            return JointVec::zeros();
        };
        let qd = j.transpose() * (a * v_m_s);
        if qd.iter().all(|v| v.is_finite()) {
            qd
        } else {
            JointVec::zeros()
        }
    }

    /// Checks `sol` against every constraint, recomputing FK rather than trusting its fields.
    ///
    /// # Errors
    /// [`IkError::NotFinite`], or [`IkError::Violated`] naming the first failed constraint in the
    /// order: joint limits, position error, tilt cone, link below the table, pusher below the
    /// table, base column.
    ///
    /// # Real-time
    /// Allocation-free: one FK.
    pub fn validate(&self, target: &IkTarget, sol: &IkSolution) -> Result<(), IkError> {
        if !target.is_finite() || sol.q.iter().any(|v| !v.is_finite()) {
            return Err(IkError::NotFinite);
        }
        let c = self.kin.chain(&sol.q);
        match self.check(target, &sol.q, &c) {
            None => Ok(()),
            Some((constraint, value, limit)) => Err(IkError::Violated {
                constraint,
                value,
                limit,
            }),
        }
    }

    /// The first failed constraint as (name, value, bound), or `None`.
    fn check(
        &self,
        target: &IkTarget,
        q: &JointVec,
        c: &Chain,
    ) -> Option<(&'static str, f64, f64)> {
        let lim = self.kin.limits();
        for i in 0..N_JOINTS {
            if q[i] < lim.pos_min_rad[i] {
                return Some((JOINT_LIMITS, q[i], lim.pos_min_rad[i]));
            }
            if q[i] > lim.pos_max_rad[i] {
                return Some((JOINT_LIMITS, q[i], lim.pos_max_rad[i]));
            }
        }
        let err = (target.position_m - c.pusher).norm();
        if err > self.cfg.tolerance_m {
            return Some(("position error", err, self.cfg.tolerance_m));
        }
        let tilt = tilt_of(&c.tool_z);
        if tilt > self.cfg.tilt_cone_rad {
            return Some((TILT, tilt, self.cfg.tilt_cone_rad));
        }
        let low = lowest_of(c);
        let floor = self.cfg.table_z_m + self.cfg.link_clearance_m;
        if low < floor {
            return Some((LINK_BELOW_TABLE, low, floor));
        }
        let sphere_floor = self.cfg.table_z_m + self.kin.pusher_radius_m();
        // The tolerance lets a target exactly on the table plane be met from either side.
        if c.pusher.z < sphere_floor - self.cfg.tolerance_m {
            return Some((PUSHER_BELOW_TABLE, c.pusher.z, sphere_floor));
        }
        if self.in_base_column(&c.pusher) {
            return Some((BASE_COLUMN, c.pusher.xy().norm(), self.column_radius()));
        }
        None
    }

    fn column_radius(&self) -> f64 {
        self.cfg.base_column_radius_m + self.kin.pusher_radius_m()
    }

    fn in_base_column(&self, p: &Vector3<f64>) -> bool {
        let axis = self.kin.base_origin_m();
        (p.xy() - axis.xy()).norm() < self.column_radius() && p.z < axis.z
    }

    /// Runs one start of the global search and records it.
    fn try_start(
        &self,
        target: &IkTarget,
        q0: JointVec,
        gains: NullGains,
        hint: Option<&JointVec>,
        search: &mut Search,
    ) {
        let (q, c, iterations) = self.iterate(target, q0, self.cfg.max_iterations, gains, true);
        let sol = self.solution(target, q, &c, iterations);
        search.best_error_m = search.best_error_m.min(sol.position_error_m);
        match self.check(target, &q, &c) {
            None => {
                let score = match hint {
                    Some(h) => (q - h).norm_squared(),
                    None => sol.tilt_rad + 0.1 * self.limit_proximity(&q),
                };
                if search.best.is_none_or(|(_, s)| score < s) {
                    search.best = Some((sol, score));
                }
            }
            Some((reason, value, limit)) => {
                // Report the constraint of the candidate that came closest to valid; a candidate
                // that missed its target says "out of reach" whatever else it broke.
                let (reason, miss) = if sol.converged {
                    (reason, (value - limit).abs() / limit.abs().max(1e-3))
                } else {
                    (OUT_OF_REACH, 1e6 + sol.position_error_m)
                };
                if search.failure.is_none_or(|(_, m)| miss < m) {
                    search.failure = Some((reason, miss));
                }
            }
        }
    }

    /// Mean squared normalised distance from mid-range, in [0, 1].
    fn limit_proximity(&self, q: &JointVec) -> f64 {
        let lim = self.kin.limits();
        let mut s = 0.0;
        for i in 0..N_JOINTS {
            let mid = 0.5 * (lim.pos_min_rad[i] + lim.pos_max_rad[i]);
            let half = 0.5 * (lim.pos_max_rad[i] - lim.pos_min_rad[i]);
            s += ((q[i] - mid) / half).powi(2);
        }
        s / N_JOINTS as f64
    }

    /// The joint 7 angle that gives tool yaw `yaw` at `q` (other joints as given), wrapped and
    /// clamped into joint 7's limits.
    fn q7_for_yaw(&self, q: &JointVec, yaw: f64) -> f64 {
        let mut q0 = *q;
        q0[6] = 0.0;
        let c = self.kin.chain(&q0);
        let yaw0 = c.tool_x.y.atan2(c.tool_x.x);
        // Joint 7 turns the tool about its own axis; seen from above that changes the yaw with
        // the sign of the axis' vertical component (negative when pointing down).
        let s = if c.axis[6].z < 0.0 { -1.0 } else { 1.0 };
        let lim = self.kin.limits();
        wrap_angle(s * wrap_angle(yaw - yaw0)).clamp(lim.pos_min_rad[6], lim.pos_max_rad[6])
    }

    fn sanitize(&self, q: &JointVec) -> JointVec {
        let lim = self.kin.limits();
        JointVec::from_fn(|i, _| {
            if q[i].is_finite() {
                q[i].clamp(lim.pos_min_rad[i], lim.pos_max_rad[i])
            } else {
                0.5 * (lim.pos_min_rad[i] + lim.pos_max_rad[i])
            }
        })
    }

    fn solution(&self, target: &IkTarget, q: JointVec, c: &Chain, iterations: usize) -> IkSolution {
        let position_error_m = (target.position_m - c.pusher).norm();
        IkSolution {
            q,
            position_error_m,
            tilt_rad: tilt_of(&c.tool_z),
            iterations,
            converged: position_error_m <= self.cfg.tolerance_m,
        }
    }

    /// The iteration shared by both solves. With `settle`, it keeps going after reaching the
    /// tolerance until the null-space step is small (the global solve wants the redundancy at
    /// its optimum); without, it stops at the tolerance (the tracker wants few iterations).
    fn iterate(
        &self,
        target: &IkTarget,
        mut q: JointVec,
        max_iters: usize,
        gains: NullGains,
        settle: bool,
    ) -> (JointVec, Chain, usize) {
        let mut c = self.kin.chain(&q);
        let mut iterations = 0;
        // Settling stops once the null step falls below this fraction of its cap.
        let settled = 1e-3 * gains.max_step_rad;
        while iterations < max_iters {
            let e = target.position_m - c.pusher;
            let close = e.norm() <= self.cfg.tolerance_m;
            if close && !settle {
                break;
            }
            let (q_next, null_norm) = self.step(target, &q, &c, &e, gains);
            q = q_next;
            c = self.kin.chain(&q);
            iterations += 1;
            if settle && close && null_norm < settled {
                break;
            }
        }
        if settle && (target.position_m - c.pusher).norm() > self.cfg.tolerance_m {
            // Polish the position with the redundancy frozen: the settled null motion may have
            // left a second-order error.
            let frozen = NullGains {
                gain: 0.0,
                max_step_rad: 0.0,
            };
            for _ in 0..10 {
                let e = target.position_m - c.pusher;
                if e.norm() <= self.cfg.tolerance_m {
                    break;
                }
                q = self.step(target, &q, &c, &e, frozen).0;
                c = self.kin.chain(&q);
                iterations += 1;
            }
        }
        (q, c, iterations)
    }

    /// `(J J^T + lambda^2 I)^-1` with lambda fading in below the manipulability threshold
    /// (Nakamura's damping schedule), `None` if even the damped matrix is singular.
    fn damped_inverse(&self, j: &Matrix3x7<f64>) -> Option<Matrix3<f64>> {
        let jjt = j * j.transpose();
        let w = jjt.determinant().max(0.0).sqrt();
        let w0 = self.cfg.manipulability_threshold;
        let lambda2 = if w < w0 {
            self.cfg.damping.powi(2) * (1.0 - w / w0).powi(2)
        } else {
            0.0
        };
        (jjt + Matrix3::identity() * lambda2)
            .try_inverse()
            .or_else(|| (jjt + Matrix3::identity() * self.cfg.damping.powi(2)).try_inverse())
    }

    /// One DLS step with null-space descent, joints that would leave their limits locked.
    fn step(
        &self,
        target: &IkTarget,
        q: &JointVec,
        c: &Chain,
        e: &Vector3<f64>,
        gains: NullGains,
    ) -> (JointVec, f64) {
        let lim = self.kin.limits();
        let j_full = Kinematics::position_jacobian_of(c);
        let grad = if gains.max_step_rad > 0.0 {
            self.cost_gradient(target, q, c)
        } else {
            JointVec::zeros()
        };
        // Joints at a limit that the step pushes further out are removed from the problem and
        // the step recomputed, so the others make up for them (at most one pass per joint).
        let mut free = JointVec::repeat(1.0);
        let mut dq = JointVec::zeros();
        let mut null_norm = 0.0;
        for _ in 0..N_JOINTS {
            let mut j = j_full;
            for i in 0..N_JOINTS {
                if free[i] == 0.0 {
                    j.set_column(i, &Vector3::zeros());
                }
            }
            let Some(a) = self.damped_inverse(&j) else {
                return (*q, 0.0);
            };
            let j_pinv = j.transpose() * a;
            let mut task = j_pinv * e;
            let n = task.norm();
            if n > self.cfg.max_step_rad {
                task *= self.cfg.max_step_rad / n;
            }
            let z = -gains.gain * grad.component_mul(&free);
            let n1 = SMatrix::<f64, N_JOINTS, N_JOINTS>::identity() - j_pinv * j;
            let mut null = n1 * z;
            let mut cancel = JointVec::zeros();
            if gains.max_step_rad > 0.0
                && self.cfg.tilt_task_gain > 0.0
                && let Some((m_pinv, j2, e2)) = self.tilt_task(c, &free, &n1)
            {
                // The drift (gradient and tilt correction) is rate-limited; cancelling the
                // rotation the position step would cause is not, since it scales with that step.
                null += m_pinv * (e2 - j2 * null);
                cancel = -(m_pinv * (j2 * task));
                let cn = cancel.norm();
                if cn > self.cfg.max_step_rad {
                    cancel *= self.cfg.max_step_rad / cn;
                }
            }
            let nn = null.norm();
            if nn > gains.max_step_rad {
                null *= gains.max_step_rad / nn;
            }
            null_norm = null.norm();
            dq = task + cancel + null;
            let mut locked_any = false;
            for i in 0..N_JOINTS {
                let next = q[i] + dq[i];
                if free[i] != 0.0 && (next < lim.pos_min_rad[i] || next > lim.pos_max_rad[i]) {
                    free[i] = 0.0;
                    locked_any = true;
                }
            }
            if !locked_any {
                break;
            }
        }
        let q_next =
            JointVec::from_fn(|i, _| (q[i] + dq[i]).clamp(lim.pos_min_rad[i], lim.pos_max_rad[i]));
        if q_next.iter().all(|v| v.is_finite()) {
            (q_next, null_norm)
        } else {
            (*q, 0.0)
        }
    }

    /// The second-priority task: turn the tool z axis towards world -z inside the null space of
    /// the position task (task-priority resolution, Nakamura 1987: `dq2 = (J2 N1)# (e2 - J2
    /// dq1)`). A gradient in the null space alone is too weak for this: the minimum-norm position
    /// step rotates the tool as the target moves, and the term `- J2 dq1` cancels exactly that.
    /// `J2` holds the horizontal components of `axis_i x z_tool`, `e2` a fraction of the tool
    /// axis' horizontal part. Returns `((J2 N1)#, J2, e2)`.
    #[allow(clippy::type_complexity)]
    fn tilt_task(
        &self,
        c: &Chain,
        free: &JointVec,
        n1: &SMatrix<f64, N_JOINTS, N_JOINTS>,
    ) -> Option<(
        SMatrix<f64, N_JOINTS, 2>,
        SMatrix<f64, 2, N_JOINTS>,
        Vector2<f64>,
    )> {
        let t = c.tool_z;
        let horiz = t.xy();
        let h = horiz.norm();
        // Pointing up (or sideways) the horizontal part no longer measures tilt: push it towards
        // horizontal at unit rate; straight up is a singular point left to the gradient.
        let e2 = if t.z < 0.0 {
            -self.cfg.tilt_task_gain * horiz
        } else if h > 1e-6 {
            -horiz / h
        } else {
            return None;
        };
        let mut j2 = SMatrix::<f64, 2, N_JOINTS>::zeros();
        for i in 0..N_JOINTS {
            let d = c.axis[i].cross(&t) * free[i];
            j2[(0, i)] = d.x;
            j2[(1, i)] = d.y;
        }
        let m = j2 * n1;
        let mmt = m * m.transpose() + Matrix2::identity() * self.cfg.tilt_task_damping.powi(2);
        let inv = mmt.try_inverse()?;
        Some((m.transpose() * inv, j2, e2))
    }

    /// Gradient of the secondary cost at `q`. Analytic: a world direction `d` carried by the
    /// chain changes with joint `i` as `axis_i x d`, a point `p` beyond joint `i` as
    /// `axis_i x (p - origin_i)`.
    fn cost_gradient(&self, target: &IkTarget, q: &JointVec, c: &Chain) -> JointVec {
        let cfg = &self.cfg;
        let lim = self.kin.limits();
        let mut g = JointVec::zeros();
        // Tilt: cost 1 + z_tool.z = 1 - cos(tilt).
        for i in 0..N_JOINTS {
            g[i] += cfg.tilt_weight * c.axis[i].cross(&c.tool_z).z;
        }
        // Joint limits: quadratic inside the margin.
        let m = cfg.limit_margin_rad;
        for i in 0..N_JOINTS {
            let lo = q[i] - lim.pos_min_rad[i];
            let hi = lim.pos_max_rad[i] - q[i];
            if lo < m {
                g[i] -= cfg.limit_weight * 2.0 * (m - lo);
            }
            if hi < m {
                g[i] += cfg.limit_weight * 2.0 * (m - hi);
            }
        }
        // Table: quadratic below h for each checked point; joint k's origin moves with joints
        // before k only, the stem with all of them.
        let h = cfg.table_z_m + cfg.link_clearance_m + cfg.table_margin_m;
        let push_up = |p: &Vector3<f64>, joints: usize, g: &mut JointVec| {
            if p.z < h {
                let k = cfg.table_weight * 2.0 * (h - p.z);
                for i in 0..joints {
                    let r = p - c.origin[i];
                    // d p.z / d q_i = (axis_i x r).z
                    g[i] -= k * (c.axis[i].x * r.y - c.axis[i].y * r.x);
                }
            }
        };
        for k in 1..N_JOINTS {
            push_up(&c.origin[k], k, &mut g);
        }
        push_up(&c.stem_ends[0], N_JOINTS, &mut g);
        push_up(&c.stem_ends[1], N_JOINTS, &mut g);
        // Yaw preference: cost 1 - cos(yaw - target), only where the heading is defined.
        if let Some(yaw_t) = target.yaw_rad {
            let x = c.tool_x;
            let rho2 = x.x * x.x + x.y * x.y;
            if rho2 > 1e-4 {
                let s = cfg.yaw_weight * (x.y.atan2(x.x) - yaw_t).sin() / rho2;
                for i in 0..N_JOINTS {
                    let dx = c.axis[i].cross(&x);
                    g[i] += s * (x.x * dx.y - x.y * dx.x);
                }
            }
        }
        g
    }
}

/// The global search's running state.
struct Search {
    /// Best valid solution and its score (lower is better).
    best: Option<(IkSolution, f64)>,
    /// Smallest position error seen.
    best_error_m: f64,
    /// The failed constraint of the candidate closest to valid, and by how much it missed.
    failure: Option<(&'static str, f64)>,
}

impl Default for Search {
    fn default() -> Self {
        Self {
            best: None,
            best_error_m: f64::INFINITY,
            failure: None,
        }
    }
}
