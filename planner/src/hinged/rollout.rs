//! Pair pushes integrated over time, and the Coulomb-equivalent speed scaling.

use slp_hal::PlanarPose;

use super::pair::{
    ANCHOR_TOLERANCE_M, HingedPair, LIMIT_EPS_RAD, PairOutcome, PairPush, PairSolution, wrap,
};
use crate::error::{PlannerError, finite};
use crate::push::{Contact, ContactMode, PusherMotion, STRAIGHT_STEPS, advance, rotate};
use crate::viscous::Viscous;

/// The longest RK4 step of a [`PusherMotion::BodyNormal`] pair push, in metres of pusher travel
/// (a quasi-static push's state moves with the pusher's travel, not with time). 5 mm: over the
/// planner's 8 cm push, against steps four times shorter, over the test's geometries, edges,
/// offsets and start bends, the median error is 3e-7 m or rad and the worst 8e-5 (a push that
/// folds the pair by two radians).
pub const BODY_NORMAL_STEP_M: f64 = 0.005;

/// Secant steps that find where, inside an RK4 step, the bend reaches its limit.
const EVENT_ITERATIONS: usize = 6;

/// How close to the limit the secant's bend must come, radians.
const EVENT_TOLERANCE_RAD: f64 = 1e-10;

impl HingedPair {
    /// The viscous pair equivalent to two Coulomb boxes for `push`: box `i` with friction times
    /// weight `mu_weight_n[i]` and the Coulomb-equivalent length `c_m[i]`
    /// ([`crate::CoulombPatch::equivalent_c_m`]) gets `alpha1_i = mu_i W_i / s_i`,
    /// `alpha2_i = alpha1_i c_i^2`, with `s_i = sqrt(|v_i|^2 + c_i^2 w_i^2)` the box's mean
    /// speed over the push (the ellipsoidal limit surface: pure translation resisted by
    /// `mu W`, pure rotation by `mu W c`). Viscous damping is proportional to speed and Coulomb
    /// friction is not, so a box dragged slowly resists a Coulomb push more than one viscous
    /// coefficient for both would say; `s_i` comes from the pair's own prediction, iterated
    /// `iterations` times from `s_i` = the pusher's speed. The kinematics depend only on the
    /// ratio of the `alpha1`s and the `c`s.
    ///
    /// # Errors
    /// Non-positive or non-finite inputs; the push's errors.
    pub fn coulomb_equivalent(
        &self,
        push: &PairPush,
        mu_weight_n: [f64; 2],
        c_m: [f64; 2],
        iterations: usize,
    ) -> Result<Self, PlannerError> {
        for v in mu_weight_n.into_iter().chain(c_m) {
            finite(v, "Coulomb equivalent input")?;
            if v <= 0.0 {
                return Err(PlannerError::BadParameter {
                    name: "mu_weight_n or c_m",
                    value: v,
                    expected: "> 0",
                });
            }
        }
        self.check_push(push)?;
        let v0 = push.single(self).pusher_travel_m() / push.duration_s;
        let at = |s: [f64; 2]| -> Result<Self, PlannerError> {
            let a = [0, 1].map(|i| mu_weight_n[i] / s[i].max(1e-3 * v0));
            self.with_params([
                Viscous::new(a[0], a[0] * c_m[0] * c_m[0])?,
                Viscous::new(a[1], a[1] * c_m[1] * c_m[1])?,
            ])
        };
        let mut pair = at([v0, v0])?;
        for _ in 0..iterations {
            let out = pair.simulate(push)?;
            let s = [0, 1].map(|i| {
                let (a, b) = (push.start[i], out.poses[i]);
                let d = (b.x_m - a.x_m).hypot(b.y_m - a.y_m);
                let w = wrap(b.theta_rad - a.theta_rad);
                d.hypot(c_m[i] * w) / push.duration_s
            });
            pair = at(s)?;
        }
        Ok(pair)
    }

    /// Checks a pair push: the single-box checks of [`Push::check`](crate::push::Push::check) on the pushed box, `pushed`
    /// in 0..2, start poses that respect the hinge.
    ///
    /// # Errors
    /// The matching [`PlannerError`].
    pub fn check_push(&self, push: &PairPush) -> Result<(), PlannerError> {
        if push.pushed > 1 {
            return Err(PlannerError::BadParameter {
                name: "pushed",
                value: push.pushed as f64,
                expected: "0 or 1",
            });
        }
        push.single(self).check()?;
        let other = push.start[1 - push.pushed];
        if !other.is_finite() {
            return Err(PlannerError::NotFinite {
                what: "other box's start pose",
            });
        }
        let gap = self.anchor_gap_m(&push.start);
        if gap > ANCHOR_TOLERANCE_M {
            return Err(PlannerError::BadParameter {
                name: "anchor gap at the start poses, m",
                value: gap,
                expected: "<= 0.002 (the start poses must respect the hinge)",
            });
        }
        if let Some([lo, hi]) = self.bend_limits_rad {
            let bend = push.start[1].theta_rad - push.start[0].theta_rad;
            if bend < lo - 1e-6 || bend > hi + 1e-6 {
                return Err(PlannerError::BadParameter {
                    name: "start bend, rad",
                    value: bend,
                    expected: "within the pair's bend limits",
                });
            }
        }
        Ok(())
    }

    /// Integrates a pair push (see the module docs).
    ///
    /// # Errors
    /// [`HingedPair::check_push`]'s errors and the solve's.
    pub fn simulate(&self, push: &PairPush) -> Result<PairOutcome, PlannerError> {
        self.check_push(push)?;
        let (velocity_m_s, mu_pusher) = match push.motion {
            PusherMotion::BodyNormal { speed_m_s } => {
                let mut out = None;
                self.body_normal(push, speed_m_s, &[push.duration_s], &mut |_, o| {
                    out = Some(o);
                })?;
                return out.ok_or(PlannerError::NoSolution {
                    what: "hinged pair push: no outcome",
                });
            }
            PusherMotion::WorldStraight {
                velocity_m_s,
                mu_pusher,
            } => (velocity_m_s, mu_pusher),
        };
        // The pusher's centre moves along a straight world line: midpoint steps with the
        // contact re-closed after each.
        let p = push.pushed;
        let size = self.sizes[p];
        let n = push.edge.inward_normal();
        let bend0 = push.start[1].theta_rad - push.start[0].theta_rad;
        let sign = if p == 0 { 1.0 } else { -1.0 };
        let mut phi = sign * bend0;
        let mut pose = push.start[p];
        let mut overlapped = false;
        let (hh, half_edge) = push.edge.half_extents(size);
        let r = push.pusher_radius_m;
        let c0 = pose.transform_point(push.edge.contact_point(size, push.offset_m));
        let n0 = rotate(pose.theta_rad, n);
        let q0 = [c0[0] - r * n0[0], c0[1] - r * n0[1]];
        let dt = push.duration_s / STRAIGHT_STEPS as f64;
        let speed = velocity_m_s[0].hypot(velocity_m_s[1]);
        let tol = 1e-9 + 1e-6 * hh + 0.1 * speed * dt;
        let t_dir = push.edge.tangent();
        let contact_at = |pp: PlanarPose, t: f64| -> Option<(Contact, f64)> {
            let q = [q0[0] + velocity_m_s[0] * t, q0[1] + velocity_m_s[1] * t];
            let qb = pp.inverse_transform_point(q);
            let foot = [qb[0] + r * n[0], qb[1] + r * n[1]];
            let depth = foot[0] * n[0] + foot[1] * n[1] + hh;
            let u = foot[0] * t_dir[0] + foot[1] * t_dir[1];
            if depth < -tol || u.abs() > half_edge {
                return None;
            }
            Some((
                Contact {
                    point_m: [-hh * n[0] + u * t_dir[0], -hh * n[1] + u * t_dir[1]],
                    normal: n,
                    pusher_velocity_m_s: rotate(-pp.theta_rad, velocity_m_s),
                    mu_pusher,
                },
                depth,
            ))
        };
        let mut force = 0.0;
        let mut time = 0.0;
        for k in 0..STRAIGHT_STEPS {
            let t = k as f64 * dt;
            let Some((c, _)) = contact_at(pose, t) else {
                continue;
            };
            let s1 = self.solve_at(p, sign * phi, &c)?;
            if s1.mode == ContactMode::Separating {
                continue;
            }
            let rel = |s: &PairSolution| s.twists[1 - p].w_rad_s - s.twists[p].w_rad_s;
            let mid = advance(pose, s1.twists[p], 0.5 * dt);
            let phi_mid = sign * self.clamp_bend(sign * (phi + 0.5 * dt * rel(&s1)));
            let s2 = match contact_at(mid, t + 0.5 * dt) {
                Some((c2, _)) => self.solve_at(p, sign * phi_mid, &c2)?,
                None => s1,
            };
            pose = advance(pose, s2.twists[p], dt);
            phi = sign * self.clamp_bend(sign * (phi + dt * rel(&s2)));
            force += s2.force_n[0].hypot(s2.force_n[1]) * dt;
            time += dt;
            if let Some((_, depth)) = contact_at(pose, t + dt) {
                let nw = rotate(pose.theta_rad, n);
                pose.x_m += depth * nw[0];
                pose.y_m += depth * nw[1];
            }
            overlapped |= self.self_overlap(sign * phi, 0.0);
        }
        self.outcome(p, pose, phi, force, time, overlapped)
    }

    /// [`HingedPair::simulate`] of `push` cut short at each of `times_s` (ascending, in
    /// `(0, push.duration_s]`), as one integration: `each(k, outcome)` is called with the
    /// outcome at `times_s[k]`, in order. A [`PusherMotion::BodyNormal`] push is integrated
    /// once, in steps of at most [`BODY_NORMAL_STEP_M`] of travel between the times (the
    /// outcome at `push.duration_s` alone is bit for bit `simulate`'s; at the earlier times it
    /// differs from `simulate` of the shorter push by the integration error, a few
    /// micrometres); a [`PusherMotion::WorldStraight`] push is simulated once per time.
    ///
    /// # Errors
    /// [`HingedPair::check_push`]'s errors, times that are not ascending in
    /// `(0, push.duration_s]`, and the solve's: an error after some outcomes were given means the
    /// later times have none.
    pub fn simulate_times(
        &self,
        push: &PairPush,
        times_s: &[f64],
        each: &mut dyn FnMut(usize, PairOutcome),
    ) -> Result<(), PlannerError> {
        self.check_push(push)?;
        let mut prev = 0.0;
        for &t in times_s {
            if !(t > prev && t <= push.duration_s) {
                return Err(PlannerError::BadParameter {
                    name: "push time, s",
                    value: t,
                    expected: "ascending, in (0, the push's duration]",
                });
            }
            prev = t;
        }
        match push.motion {
            PusherMotion::BodyNormal { speed_m_s } => {
                self.body_normal(push, speed_m_s, times_s, each)
            }
            PusherMotion::WorldStraight { .. } => {
                for (k, &duration_s) in times_s.iter().enumerate() {
                    each(
                        k,
                        self.simulate(&PairPush {
                            duration_s,
                            ..*push
                        })?,
                    );
                }
                Ok(())
            }
        }
    }

    /// RK4 on `(x_p, y_p, theta_p, bend)` of a checked body-normal push, one outcome per time of
    /// `times_s` (checked ascending): each interval between them in the fewest equal steps no
    /// longer than [`BODY_NORMAL_STEP_M`] of travel.
    fn body_normal(
        &self,
        push: &PairPush,
        speed_m_s: f64,
        times_s: &[f64],
        each: &mut dyn FnMut(usize, PairOutcome),
    ) -> Result<(), PlannerError> {
        let p = push.pushed;
        let size = self.sizes[p];
        let n = push.edge.inward_normal();
        let bend0 = push.start[1].theta_rad - push.start[0].theta_rad;
        // The other box's heading relative to the pushed one, unwrapped from the start's.
        let sign = if p == 0 { 1.0 } else { -1.0 };
        let contact = Contact {
            point_m: push.edge.contact_point(size, push.offset_m),
            normal: n,
            pusher_velocity_m_s: [speed_m_s * n[0], speed_m_s * n[1]],
            mu_pusher: 0.0,
        };
        let deriv = |s: [f64; 4]| -> Result<([f64; 4], f64), PlannerError> {
            let sol = self.solve_at(p, self.clamp_bend(sign * s[3]), &contact)?;
            let tw = sol.twists[p];
            let v = rotate(s[2], [tw.vx_m_s, tw.vy_m_s]);
            let wo = sol.twists[1 - p].w_rad_s;
            Ok((
                [v[0], v[1], tw.w_rad_s, wo - tw.w_rad_s],
                sol.force_n[0].hypot(sol.force_n[1]),
            ))
        };
        let add = |s: [f64; 4], k: [f64; 4], c: f64| {
            [
                s[0] + c * k[0],
                s[1] + c * k[1],
                s[2] + c * k[2],
                s[3] + c * k[3],
            ]
        };
        // One RK4 step of length h: the new state (bend not clamped) and the force's integral.
        let rk4 = |s: [f64; 4], h: f64| -> Result<([f64; 4], f64), PlannerError> {
            let (k1, f1) = deriv(s)?;
            let (k2, f2) = deriv(add(s, k1, 0.5 * h))?;
            let (k3, f3) = deriv(add(s, k2, 0.5 * h))?;
            let (k4, f4) = deriv(add(s, k3, h))?;
            let mut n = s;
            for i in 0..4 {
                n[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
            }
            Ok((n, h / 6.0 * (f1 + 2.0 * f2 + 2.0 * f3 + f4)))
        };
        let h_max = BODY_NORMAL_STEP_M / speed_m_s.abs();
        let start = push.start[p];
        let mut s = [start.x_m, start.y_m, start.theta_rad, sign * bend0];
        let mut force = 0.0;
        let mut overlapped = false;
        let mut t0 = 0.0;
        for (k, &t1) in times_s.iter().enumerate() {
            // The fewest steps no longer than h_max (a hair of slack so that a push of a
            // whole number of steps takes that many).
            let steps = (((t1 - t0) / h_max) - 1e-9).ceil().max(1.0);
            let h = (t1 - t0) / steps;
            for _ in 0..steps as usize {
                let (next, f) = rk4(s, h)?;
                // A step that carries the bend past a limit: the lock sets in inside it, a kink
                // a fixed step would cross at first order. Step to the limit (secant on the
                // fraction of the step), then on from there.
                let (b0, b1) = (sign * s[3], sign * next[3]);
                let limit = match self.bend_limits_rad {
                    Some([_, hi]) if b0 < hi - LIMIT_EPS_RAD && b1 > hi => Some(hi),
                    Some([lo, _]) if b0 > lo + LIMIT_EPS_RAD && b1 < lo => Some(lo),
                    _ => None,
                };
                if let Some(limit) = limit {
                    let (mut t_lo, mut b_lo) = (0.0, b0);
                    let (mut t_hi, mut b_hi) = (1.0, b1);
                    let mut at = (s, 0.0, 0.0);
                    for _ in 0..EVENT_ITERATIONS {
                        let tau = (t_lo + (limit - b_lo) / (b_hi - b_lo) * (t_hi - t_lo))
                            .clamp(t_lo, t_hi);
                        let (a, fa) = rk4(s, tau * h)?;
                        let b = sign * a[3];
                        at = (a, tau, fa);
                        if (b - limit).abs() <= EVENT_TOLERANCE_RAD {
                            break;
                        }
                        if (b - limit) * (b1 - b0) < 0.0 {
                            (t_lo, b_lo) = (tau, b);
                        } else {
                            (t_hi, b_hi) = (tau, b);
                        }
                    }
                    let (mut a, tau, fa) = at;
                    a[3] = sign * self.clamp_bend(sign * a[3]);
                    force += fa;
                    overlapped |= self.self_overlap(sign * a[3], 0.0);
                    let (rest, fr) = rk4(a, (1.0 - tau) * h)?;
                    s = rest;
                    force += fr;
                } else {
                    s = next;
                    force += f;
                }
                s[3] = sign * self.clamp_bend(sign * s[3]);
                overlapped |= self.self_overlap(sign * s[3], 0.0);
            }
            let pose = PlanarPose::new(s[0], s[1], s[2]);
            each(k, self.outcome(p, pose, s[3], force, t1, overlapped)?);
            t0 = t1;
        }
        Ok(())
    }

    /// The outcome of a push of box `p` that left it at `pose` with the other box's relative
    /// heading `phi` (the bend times the sign of `p`).
    fn outcome(
        &self,
        p: usize,
        pose: PlanarPose,
        phi: f64,
        force_integral: f64,
        contact_time: f64,
        overlapped: bool,
    ) -> Result<PairOutcome, PlannerError> {
        let sign = if p == 0 { 1.0 } else { -1.0 };
        let bend = sign * phi;
        let other = self.other_pose(p, &pose, bend);
        let mut poses = [pose; 2];
        poses[1 - p] = other;
        if !poses.iter().all(PlanarPose::is_finite) {
            return Err(PlannerError::NoSolution {
                what: "hinged pair push integration left the finite range",
            });
        }
        Ok(PairOutcome {
            poses,
            bend_rad: bend,
            mean_force_n: if contact_time > 0.0 {
                force_integral / contact_time
            } else {
                0.0
            },
            contact_time_s: contact_time,
            overlapped,
        })
    }
}
