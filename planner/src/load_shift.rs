//! Coulomb friction of a box whose support loads follow the push.
//!
//! A pusher's force `f` acts at the push height `z_p` above the table, the table's friction
//! `-f` at the table: together a tipping moment `z_p z x f` that the table's normal forces must
//! balance, so the centre of pressure moves forward by `z_p f / W` (`mu z_p` for a box sliding
//! straight: 4 mm at 0.2 and 16 mm at 0.8 for a 2 cm push height). A box that turns is pushed
//! about that moved centre, not its middle: it drifts sideways by the turn times the shift.
//!
//! [`LoadShifted`] models the box as rigid on equal, linear, unilateral supports (the points
//! of a [`CoulombPatch`] grid): the table's normal force at support `i` is
//! `N_i = max(0, d + a x_i + b y_i)` with `sum N_i = W` and `sum N_i (x_i, y_i) = z_p f`, so
//! supports behind a large shift lift off. The push is solved as [`CoulombPatch`]'s with those
//! loads, at the fixed point where the loads are those of the force they produce. The
//! simulator's boxes are such a box (equal supports, its table friction the planar Coulomb
//! solve); it pushes at the pusher's centre height.
//!
//! Not modelled: the pusher's vertical friction on the face (the simulator's pusher carries part
//! of the weight with it), the time the load takes to shift, and tipping (an error).
//!
//! [`LearnedLoadShift`] learns the one unknown, the box-table friction, from outcomes. In the
//! simulator (`tests/learn_accuracy.rs`, seed 1, through the camera, along the commanded track)
//! it predicts the pushes from the third on within 2.9 mm and 0.9 degree on 12 x 5 cm boxes at
//! 0.2 and 0.8, within 2.2 mm and 2.9 degrees on an 8 x 6 cm box at 0.5, and within 5.1 mm and
//! 5.4 degrees on 4 cm boxes (the viscous RLS along the same track: 6.4 mm and 6.5 degrees).

use slp_hal::PlanarPose;

use crate::coulomb::{CoulombPatch, SupportPoint};
use crate::error::{PlannerError, finite};
use crate::kalman::{NormalEquations, add_drift};
use crate::learner::{Observation, PusherTrack};
use crate::model::{MotionModel, Prediction};
use crate::push::{Contact, ContactSolution, Push, PushOutcome, QuasiStatic, simulate};

/// Fixed-point iterations on the force at most.
pub const MAX_FIXED_POINT: usize = 30;
/// The fixed point's tolerance on the force, as a fraction of the weight.
pub const FIXED_POINT_TOL: f64 = 1e-3;
/// Active-set passes of the unilateral load solve at most.
const MAX_ACTIVE_SET: usize = 64;

/// A box on equal, unilateral support points whose loads follow the push's tipping moment.
#[derive(Debug, Clone, PartialEq)]
pub struct LoadShifted {
    points_m: Vec<[f64; 2]>,
    mu: f64,
    weight_n: f64,
    push_height_m: f64,
}

impl LoadShifted {
    /// Equal supports at `points_m` (body axes, m), box-table friction `mu`, weight `weight_n`,
    /// pushed at `push_height_m` above the table.
    ///
    /// # Errors
    /// Fewer than three points or points on one line (no tipping moment can be carried), a
    /// non-finite coordinate, a non-positive friction or weight, a negative or non-finite push
    /// height.
    pub fn from_points(
        points_m: &[[f64; 2]],
        mu: f64,
        weight_n: f64,
        push_height_m: f64,
    ) -> Result<Self, PlannerError> {
        for p in points_m {
            finite(p[0], "support point x")?;
            finite(p[1], "support point y")?;
        }
        // Checks friction and weight.
        CoulombPatch::equal_points(points_m, mu, weight_n)?;
        finite(push_height_m, "push height")?;
        if push_height_m < 0.0 {
            return Err(PlannerError::BadParameter {
                name: "push_height_m",
                value: push_height_m,
                expected: ">= 0",
            });
        }
        if moment_matrix(points_m, &vec![true; points_m.len()])
            .try_inverse()
            .is_none()
        {
            return Err(PlannerError::BadParameter {
                name: "support points",
                value: points_m.len() as f64,
                expected: "at least three, not on one line",
            });
        }
        Ok(Self {
            points_m: points_m.to_vec(),
            mu,
            weight_n,
            push_height_m,
        })
    }

    /// The centres of `n x n` equal cells of a `length_m x width_m` footprint (the simulator's
    /// support grid), as [`LoadShifted::from_points`].
    ///
    /// # Errors
    /// As [`CoulombPatch::grid`], and `n < 2`.
    pub fn grid(
        length_m: f64,
        width_m: f64,
        n: usize,
        mu: f64,
        weight_n: f64,
        push_height_m: f64,
    ) -> Result<Self, PlannerError> {
        crate::push::BoxSize::new(length_m, width_m).check()?;
        if n < 2 {
            return Err(PlannerError::BadParameter {
                name: "grid n",
                value: n as f64,
                expected: ">= 2",
            });
        }
        let mut pts = Vec::with_capacity(n * n);
        for i in 0..n {
            for j in 0..n {
                pts.push([
                    length_m * ((i as f64 + 0.5) / n as f64 - 0.5),
                    width_m * ((j as f64 + 0.5) / n as f64 - 0.5),
                ]);
            }
        }
        Self::from_points(&pts, mu, weight_n, push_height_m)
    }

    /// The support points, body axes, m.
    #[must_use]
    pub fn points_m(&self) -> &[[f64; 2]] {
        &self.points_m
    }

    /// The table's normal force on each support (N, in [`Self::points_m`] order) while the
    /// pusher's horizontal force on the box is `force_n` (body axes, N).
    ///
    /// # Errors
    /// A non-finite force; [`PlannerError::NoSolution`] when the centre of pressure
    /// `z_p f / W` leaves the supports (the push tips the box).
    pub fn loads(&self, force_n: [f64; 2]) -> Result<Vec<f64>, PlannerError> {
        finite(force_n[0], "pusher force x")?;
        finite(force_n[1], "pusher force y")?;
        let target = nalgebra::Vector3::new(
            self.weight_n,
            self.push_height_m * force_n[0],
            self.push_height_m * force_n[1],
        );
        let n = self.points_m.len();
        let mut active = vec![true; n];
        let mut out = vec![0.0; n];
        for _ in 0..MAX_ACTIVE_SET {
            let tipped = PlannerError::NoSolution {
                what: "the push tips the box: its centre of pressure leaves the supports",
            };
            let inv = moment_matrix(&self.points_m, &active)
                .try_inverse()
                .ok_or(tipped)?;
            let plane = inv * target;
            let mut changed = false;
            for ((p, on), o) in self.points_m.iter().zip(active.iter_mut()).zip(&mut out) {
                let v = plane[0] + plane[1] * p[0] + plane[2] * p[1];
                let now = v > 0.0;
                *o = v.max(0.0);
                changed |= now != *on;
                *on = now;
            }
            if !changed {
                // The plane through the carrying supports balances the moment exactly; a
                // balance the supports cannot reach leaves a support on the wrong side.
                return Ok(out);
            }
            if !active.iter().any(|a| *a) {
                return Err(tipped);
            }
        }
        Err(PlannerError::NoSolution {
            what: "support loads did not settle (the push is at the tipping limit)",
        })
    }

    /// The friction patch carrying the loads of `force_n`.
    fn patch_for(&self, force_n: [f64; 2]) -> Result<CoulombPatch, PlannerError> {
        let loads = self.loads(force_n)?;
        let pts: Vec<SupportPoint> = self
            .points_m
            .iter()
            .zip(&loads)
            .map(|(p, &w)| SupportPoint {
                x_m: p[0],
                y_m: p[1],
                weight: w,
            })
            .collect();
        CoulombPatch::from_points(&pts, self.mu, self.weight_n)
    }
}

/// `sum [1, x, y]^T [1, x, y]` over the active points.
fn moment_matrix(points_m: &[[f64; 2]], active: &[bool]) -> nalgebra::Matrix3<f64> {
    let mut a = nalgebra::Matrix3::zeros();
    for (p, _) in points_m.iter().zip(active).filter(|(_, on)| **on) {
        let v = nalgebra::Vector3::new(1.0, p[0], p[1]);
        a += v * v.transpose();
    }
    a
}

impl QuasiStatic for LoadShifted {
    /// [`CoulombPatch`]'s push solve with the loads of the pusher force, iterated from equal
    /// loads until the force changes by under [`FIXED_POINT_TOL`] of the weight, at most
    /// [`MAX_FIXED_POINT`] times (then the last solve is the answer: the push solve's own
    /// accuracy, about 1e-3 of the force when the contact slides, is the floor; a force error
    /// of 1e-3 of the weight moves the centre of pressure by 1e-3 of the push height).
    fn solve_contact(&self, contact: &Contact) -> Result<ContactSolution, PlannerError> {
        let mut force = [0.0, 0.0];
        let mut last = None;
        for _ in 0..MAX_FIXED_POINT {
            let s = self.patch_for(force)?.solve_contact(contact)?;
            let change = (s.force_n[0] - force[0]).hypot(s.force_n[1] - force[1]);
            force = s.force_n;
            last = Some(s);
            if change <= FIXED_POINT_TOL * self.weight_n {
                break;
            }
        }
        last.ok_or(PlannerError::NoSolution {
            what: "load-shifted push: no solve",
        })
    }
}

/// Prior of the box-table friction: median 0.4, log standard deviation 0.7 (0.2 and 0.8 are
/// one standard deviation out).
const MU_PRIOR: (f64, f64) = (0.4, 0.7);
/// Gauss-Newton iterations of an update at most.
const LEARN_ITERATIONS: usize = 8;
/// Step of the finite-difference Jacobian in `ln mu`.
const LN_MU_STEP: f64 = 1e-3;

/// A pushed box modelled as [`LoadShifted`] on an `n x n` grid of its footprint (the camera's
/// size), with the box-table friction `mu` learned from the pushes' outcomes. `mu` matters to
/// the motion only through the load shift (`z_p f / W`, `f` about `mu W`), so it is learned
/// from where the box goes, not from a force. An iterated Kalman filter on `ln mu`: each update
/// explains the observed end by a rollout along the pusher's track (its friction `mu_p`
/// included); a prediction is the push primitive's.
#[derive(Debug, Clone, PartialEq)]
pub struct LearnedLoadShift {
    ln_mu: f64,
    var: f64,
    grid: usize,
    push_height_m: f64,
    noise: crate::learner::Noise,
    pushes: usize,
}

impl LearnedLoadShift {
    /// Starts from the prior (`mu` 0.4, log std 0.7) for a box pushed at `push_height_m` (the
    /// pusher's centre above the table), on a `grid x grid` layout, with `noise` (its
    /// `position_m` and `angle_rad`; `drift_log` is added to `ln mu`'s variance per push).
    ///
    /// # Errors
    /// `grid < 2`, a negative or non-finite height or noise.
    pub fn new(
        grid: usize,
        push_height_m: f64,
        noise: crate::learner::Noise,
    ) -> Result<Self, PlannerError> {
        LoadShifted::grid(0.1, 0.1, grid, MU_PRIOR.0, 1.0, push_height_m)?;
        for (v, what) in [
            (noise.position_m, "position noise"),
            (noise.angle_rad, "angle noise"),
            (noise.drift_log, "drift"),
        ] {
            finite(v, what)?;
            if v < 0.0 || (what != "drift" && v == 0.0) {
                return Err(PlannerError::BadParameter {
                    name: what,
                    value: v,
                    expected: "> 0 (drift >= 0)",
                });
            }
        }
        Ok(Self {
            ln_mu: MU_PRIOR.0.ln(),
            var: MU_PRIOR.1 * MU_PRIOR.1,
            grid,
            push_height_m,
            noise,
            pushes: 0,
        })
    }

    /// The friction estimate and its log standard deviation.
    #[must_use]
    pub fn mu(&self) -> (f64, f64) {
        (self.ln_mu.exp(), self.var.sqrt())
    }

    /// Updates applied.
    #[must_use]
    pub fn pushes(&self) -> usize {
        self.pushes
    }

    /// The viscous model's `c` that the learned model is equivalent to for a frictionless
    /// normal push at `offset_m` on `edge` of a `size` box (`c^2 = u v / w` of the load-shifted
    /// contact solve at the push's start, as [`crate::CoulombPatch::equivalent_c_at`]), and
    /// its standard deviation through `ln mu`'s (a finite-difference sensitivity). A Coulomb
    /// box has no single `c`: this is the one of that push. An offset below 1e-3 of the half
    /// edge is evaluated there (the `u -> 0` limit).
    ///
    /// # Errors
    /// A degenerate size, an offset beyond the edge or not finite, a failed solve (a push that
    /// tips the box at the estimate).
    pub fn equivalent_c_at(
        &self,
        size: crate::push::BoxSize,
        edge: crate::push::Edge,
        offset_m: f64,
    ) -> Result<(f64, f64), PlannerError> {
        let c_at = |ln_mu: f64| -> Result<f64, PlannerError> {
            let law = LoadShifted::grid(
                size.length_m,
                size.width_m,
                self.grid,
                ln_mu.exp(),
                1.0,
                self.push_height_m,
            )?;
            crate::coulomb::equivalent_c_of(&law, size, edge, offset_m)
        };
        let c = c_at(self.ln_mu)?;
        let hi = c_at(self.ln_mu + LN_MU_STEP)?;
        let lo = c_at(self.ln_mu - LN_MU_STEP)?;
        let std = (hi - lo).abs() / (2.0 * LN_MU_STEP) * self.var.sqrt();
        Ok((c, std))
    }

    /// The law of a box of `push`'s size at friction `exp(ln_mu)` (unit weight: the motion does
    /// not depend on it).
    fn law(&self, push: &Push, ln_mu: f64) -> Result<LoadShifted, PlannerError> {
        LoadShifted::grid(
            push.size.length_m,
            push.size.width_m,
            self.grid,
            ln_mu.exp(),
            1.0,
            self.push_height_m,
        )
    }

    /// The primitive (`track` `None`) or the rollout along `track`, at friction `exp(ln_mu)`.
    fn outcome(
        &self,
        push: &Push,
        track: Option<&PusherTrack>,
        ln_mu: f64,
    ) -> Result<PushOutcome, PlannerError> {
        let law = self.law(push, ln_mu)?;
        match track {
            None => simulate(&law, push),
            Some(t) => t.simulate(&law, push, t.mu_pusher),
        }
    }

    /// The outcome of `push` executed by a pusher along `track` (its friction included), at the
    /// estimate. This is the prediction to compare with what the box does when the arm follows
    /// `track`: a translating sphere whose centre follows the body point one radius outside the
    /// push point ([`crate::pusher_path`]) slips on the face at `omega * radius`, so with
    /// pusher friction the box does not do what the frictionless primitive
    /// ([`MotionModel::predict`]) says (an 8 x 6 cm box turned 42.9 degrees by the primitive
    /// turns 47.3 along its own path with friction 0.2).
    ///
    /// # Errors
    /// As [`PusherTrack::simulate`].
    pub fn predict_along(
        &self,
        push: &Push,
        track: &PusherTrack,
    ) -> Result<Prediction, PlannerError> {
        push.check()?;
        Ok(Prediction {
            outcome: self.outcome(push, Some(track), self.ln_mu)?,
            pose_std: None,
        })
    }

    /// Learns from the outcome of `push` executed by a pusher along `track` (the box's start is
    /// `push.start`). On error the model is unchanged.
    ///
    /// # Errors
    /// [`Push::check`]'s, a non-finite observation, a failed rollout (e.g. a push that tips the
    /// box at the estimate).
    pub fn update_along(
        &mut self,
        push: &Push,
        track: &PusherTrack,
        observed: &Observation,
    ) -> Result<(), PlannerError> {
        self.update_inner(push, Some(track), observed)
    }

    fn update_inner(
        &mut self,
        push: &Push,
        track: Option<&PusherTrack>,
        observed: &Observation,
    ) -> Result<(), PlannerError> {
        push.check()?;
        crate::learner::check_observation(observed)?;
        let mut var = [[self.var]];
        add_drift(&mut var, self.noise.drift_log * self.noise.drift_log, 1);
        let p0 = var[0][0];
        let x0 = self.ln_mu;
        let sigma = [
            self.noise.position_m,
            self.noise.position_m,
            self.noise.angle_rad,
        ];
        let residual = |pose: PlanarPose| {
            [
                observed.pose.x_m - pose.x_m,
                observed.pose.y_m - pose.y_m,
                slp_hal::math::wrap_angle(observed.pose.theta_rad - pose.theta_rad),
            ]
        };
        // The posterior's negative log density at `x` and its Gauss-Newton step there; `None`
        // where a rollout fails (a friction at which the push would tip the box).
        let eval = |x: f64| -> Option<(f64, f64, f64)> {
            let r = residual(self.outcome(push, track, x).ok()?.pose);
            let rh = residual(self.outcome(push, track, x + LN_MU_STEP).ok()?.pose);
            let rl = residual(self.outcome(push, track, x - LN_MU_STEP).ok()?.pose);
            let mut ne = NormalEquations::at_prior([[1.0 / p0]], [x], [x0]);
            let mut cost = 0.5 * (x - x0) * (x - x0) / p0;
            for k in 0..3 {
                // d h / d x = -(d r / d x).
                ne.add_row(&[-(rh[k] - rl[k]) / (2.0 * LN_MU_STEP)], r[k], sigma[k]);
                cost += 0.5 * (r[k] / sigma[k]).powi(2);
            }
            let (a, g) = (ne.a[0][0], ne.g[0]);
            Some((cost, g / a, a))
        };
        let Some((mut cost, mut step, mut info)) = eval(x0) else {
            return Err(PlannerError::NoSolution {
                what: "load-shift estimator: the push cannot be rolled out at the estimate",
            });
        };
        let mut x = x0;
        for _ in 0..LEARN_ITERATIONS {
            // Backtrack until the cost falls (and the rollout exists).
            let mut t = step.clamp(-1.0, 1.0);
            let mut moved = false;
            for _ in 0..12 {
                if let Some((c, s, a)) = eval(x + t)
                    && c <= cost
                {
                    x += t;
                    (cost, step, info) = (c, s, a);
                    moved = true;
                    break;
                }
                t *= 0.5;
            }
            if !moved || t.abs() < 1e-6 {
                break;
            }
        }
        if !(x.is_finite() && info.is_finite() && info > 0.0) {
            return Err(PlannerError::NoSolution {
                what: "load-shift estimator diverged",
            });
        }
        // Friction outside [0.01, 5] is no box on a table.
        self.ln_mu = x.clamp(0.01f64.ln(), 5.0f64.ln());
        self.var = 1.0 / info;
        self.pushes += 1;
        Ok(())
    }
}

impl MotionModel for LearnedLoadShift {
    /// The primitive at the estimate; `pose_std` from `ln mu`'s variance through a
    /// finite-difference sensitivity.
    fn predict(&self, push: &Push) -> Result<Prediction, PlannerError> {
        push.check()?;
        let outcome = self.outcome(push, None, self.ln_mu)?;
        let hi = self.outcome(push, None, self.ln_mu + LN_MU_STEP)?.pose;
        let lo = self.outcome(push, None, self.ln_mu - LN_MU_STEP)?.pose;
        let sd = self.var.sqrt() / (2.0 * LN_MU_STEP);
        Ok(Prediction {
            outcome,
            pose_std: Some([
                (hi.x_m - lo.x_m).abs() * sd,
                (hi.y_m - lo.y_m).abs() * sd,
                slp_hal::math::wrap_angle(hi.theta_rad - lo.theta_rad).abs() * sd,
            ]),
        })
    }

    /// Learns from the primitive as planned (see [`LearnedLoadShift::update_along`] for the
    /// executed track).
    fn update(&mut self, push: &Push, observed: &Observation) -> Result<(), PlannerError> {
        self.update_inner(push, None, observed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::push::Twist;
    use crate::push::simulate_pusher_path;

    fn moments(l: &LoadShifted, loads: &[f64]) -> [f64; 3] {
        let mut m = [0.0; 3];
        for (p, n) in l.points_m().iter().zip(loads) {
            m[0] += n;
            m[1] += n * p[0];
            m[2] += n * p[1];
        }
        m
    }

    #[test]
    fn no_force_shares_the_weight_equally_and_a_small_one_tilts_it_linearly() {
        let l = LoadShifted::grid(0.12, 0.05, 4, 0.5, 4.0, 0.02).unwrap();
        let rest = l.loads([0.0, 0.0]).unwrap();
        assert!(rest.iter().all(|n| (n - 0.25).abs() < 1e-12), "{rest:?}");
        let f = [0.3, -0.2];
        let loads = l.loads(f).unwrap();
        let m = moments(&l, &loads);
        assert!((m[0] - 4.0).abs() < 1e-12);
        assert!((m[1] - 0.02 * f[0]).abs() < 1e-12 && (m[2] - 0.02 * f[1]).abs() < 1e-12);
        // Without lift-off the linear spring solution has a closed form.
        let sx: f64 = l.points_m().iter().map(|p| p[0] * p[0]).sum();
        let sy: f64 = l.points_m().iter().map(|p| p[1] * p[1]).sum();
        for (p, n) in l.points_m().iter().zip(&loads) {
            let expect = 0.25 + 0.02 * (f[0] * p[0] / sx + f[1] * p[1] / sy);
            assert!((n - expect).abs() < 1e-12);
        }
    }

    #[test]
    fn a_large_shift_lifts_the_rear_supports_and_still_balances() {
        // 4 cm deep box, 2 cm push height, force 0.7 W: the centre of pressure 14 mm forward,
        // beyond what equal springs on all rows can carry (the rear row would pull).
        let l = LoadShifted::grid(0.04, 0.04, 4, 0.8, 3.924, 0.02).unwrap();
        let f = [0.7 * 3.924, 0.0];
        let loads = l.loads(f).unwrap();
        let m = moments(&l, &loads);
        assert!((m[0] - 3.924).abs() < 1e-9 && (m[1] - 0.02 * f[0]).abs() < 1e-9);
        assert!(m[2].abs() < 1e-12);
        assert!(loads.iter().all(|n| *n >= 0.0));
        for (p, n) in l.points_m().iter().zip(&loads) {
            if p[0] < -0.01 {
                assert_eq!(*n, 0.0, "rear support at {p:?} carries {n}");
            }
        }
    }

    #[test]
    fn a_centre_of_pressure_beyond_the_front_supports_is_a_tipping_error() {
        let l = LoadShifted::grid(0.04, 0.04, 4, 0.8, 3.924, 0.02).unwrap();
        // 0.02 * f / W = 20 mm: beyond the front row at 15 mm (a straight slide at 0.8 would
        // put it at 16 mm: at this push height a 4 cm box at 0.8 tips unless it turns).
        let e = l.loads([3.924, 0.0]).unwrap_err();
        assert!(e.to_string().contains("tips"), "{e}");
        assert!(l.loads([f64::NAN, 0.0]).is_err());
    }

    #[test]
    fn at_zero_height_it_is_the_equal_point_patch() {
        let l = LoadShifted::grid(0.08, 0.06, 4, 0.5, 3.924, 0.0).unwrap();
        let p = CoulombPatch::grid(0.08, 0.06, 4, 0.5, 3.924).unwrap();
        let c = Contact {
            point_m: [-0.04, 0.012],
            normal: [1.0, 0.0],
            pusher_velocity_m_s: [0.02, 0.0],
            mu_pusher: 0.2,
        };
        let a = l.solve_contact(&c).unwrap();
        let b = p.solve_contact(&c).unwrap();
        assert!((a.twist.w_rad_s - b.twist.w_rad_s).abs() < 1e-12);
        assert!((a.twist.vx_m_s - b.twist.vx_m_s).abs() < 1e-12);
        assert!((a.twist.vy_m_s - b.twist.vy_m_s).abs() < 1e-12);
    }

    #[test]
    fn the_shift_drifts_a_turning_box_toward_its_turn_and_balances_the_moment() {
        // An offset push on the long face at 0.8: the box turns about a centre of pressure
        // moved forward, so its centre gains a sideways velocity the flat patch does not have.
        let (mu, w, zp) = (0.8, 3.924, 0.02);
        let l = LoadShifted::grid(0.12, 0.05, 4, mu, w, zp).unwrap();
        let flat = CoulombPatch::grid(0.12, 0.05, 4, mu, w).unwrap();
        let c = Contact {
            point_m: [0.015, -0.025],
            normal: [0.0, 1.0],
            pusher_velocity_m_s: [0.0, 0.02],
            mu_pusher: 0.0,
        };
        let s = l.solve_contact(&c).unwrap();
        let s0 = flat.solve_contact(&c).unwrap();
        let t: Twist = s.twist;
        // Flat and symmetric: the centre moves only along the push.
        assert!(s0.twist.vx_m_s.abs() < 1e-9 * s0.twist.vy_m_s.abs().max(1e-12));
        // Shifted: the centre of pressure is ahead (+y) by zp f_y / W, so the centre, behind
        // it, swings opposite to the turn's motion of points ahead: v_x = +w * shift.
        let shift = zp * s.force_n[1] / w;
        assert!(shift > 0.008, "{shift}");
        assert!(t.vx_m_s * t.w_rad_s > 0.0, "{t:?}");
        // The loads it used balance that force's moment.
        let loads = l.loads(s.force_n).unwrap();
        let m = moments(&l, &loads);
        assert!((m[2] - zp * s.force_n[1]).abs() < 1e-9);
    }

    /// Outcomes generated by the load-shifted Coulomb model itself (at the true friction, along
    /// the pusher's track, with pusher friction) are explained: the estimate converges to it.
    #[test]
    fn the_learner_recovers_the_friction_of_load_shifted_outcomes() {
        use crate::learner::Noise;
        use crate::push::{BoxSize, Edge, PusherMotion};
        for (mu_true, size) in [(0.8, [0.08, 0.06]), (0.25, [0.12, 0.05])] {
            let truth = LoadShifted::grid(size[0], size[1], 4, mu_true, 1.0, 0.02).unwrap();
            let mut m = LearnedLoadShift::new(4, 0.02, Noise::default()).unwrap();
            let bs = BoxSize::new(size[0], size[1]);
            let mut pose = PlanarPose::new(0.4, 0.0, 0.3);
            for (k, frac) in [0.35, -0.25, 0.15].into_iter().enumerate() {
                let edge = Edge::ALL[k % 4];
                let (_, half) = edge.half_extents(bs);
                let push = Push {
                    start: pose,
                    size: bs,
                    edge,
                    offset_m: frac * half,
                    motion: PusherMotion::BodyNormal { speed_m_s: 0.02 },
                    duration_s: 2.5,
                    pusher_radius_m: 0.015,
                };
                let path = crate::rrt::pusher_path(&m, &push, 0.015, 26).unwrap();
                let track = PusherTrack {
                    points_m: path,
                    dt_s: 0.1,
                    mu_pusher: 0.2,
                    radius_m: 0.015,
                };
                let end =
                    simulate_pusher_path(&truth, pose, bs, edge, &track.points_m, 0.1, 0.015, 0.2)
                        .unwrap()
                        .pose;
                m.update_along(
                    &push,
                    &track,
                    &Observation {
                        pose: end,
                        mean_force_n: None,
                    },
                )
                .unwrap();
                pose = end;
            }
            let (mu, ln_std) = m.mu();
            assert_eq!(m.pushes(), 3);
            assert!(
                (mu / mu_true - 1.0).abs() < 0.05,
                "{mu_true}: learned {mu} (log std {ln_std})"
            );
            assert!(ln_std < 0.3, "{ln_std}");
        }
    }

    #[test]
    fn bad_inputs_are_errors() {
        assert!(LoadShifted::grid(0.1, 0.1, 1, 0.5, 1.0, 0.02).is_err());
        assert!(LoadShifted::grid(0.1, 0.1, 4, 0.5, 1.0, -0.01).is_err());
        assert!(LoadShifted::grid(0.1, 0.1, 4, 0.5, 1.0, f64::NAN).is_err());
        assert!(LoadShifted::grid(0.1, 0.1, 4, 0.0, 1.0, 0.02).is_err());
        assert!(LoadShifted::grid(0.0, 0.1, 4, 0.5, 1.0, 0.02).is_err());
        assert!(LearnedLoadShift::new(1, 0.02, crate::learner::Noise::default()).is_err());
        let bad_noise = crate::learner::Noise {
            position_m: 0.0,
            ..crate::learner::Noise::default()
        };
        assert!(LearnedLoadShift::new(4, 0.02, bad_noise).is_err());
        let line = [[0.0, 0.0], [0.01, 0.0], [0.02, 0.0]];
        let e = LoadShifted::from_points(&line, 0.5, 1.0, 0.02).unwrap_err();
        assert!(e.to_string().contains("line"), "{e}");
    }

    /// At push height 0 there is no load shift: the learned model's equivalent `c` is the
    /// Coulomb grid's (`CoulombPatch::equivalent_c_at`: the same `c^2 = u v / w`, from the
    /// Coulomb patch's own contact solve instead of the load-shifted one), whatever `mu`,
    /// so its uncertainty is zero. At 2 cm the shift moves it, and `ln mu`'s uncertainty shows.
    #[test]
    fn equivalent_c_is_the_coulomb_grids_without_a_load_shift_and_moves_with_one() {
        use crate::push::{BoxSize, Edge};
        let noise = crate::learner::Noise::default();
        let size = BoxSize::new(0.08, 0.06);
        let flat = LearnedLoadShift::new(4, 0.0, noise).unwrap();
        let patch = CoulombPatch::grid(0.08, 0.06, 4, 0.4, 1.0).unwrap();
        for (edge, u) in [(Edge::PosX, 0.01), (Edge::NegY, -0.02), (Edge::PosY, 0.0)] {
            let (c, sd) = flat.equivalent_c_at(size, edge, u).unwrap();
            let want = patch.equivalent_c_at(size, edge, u).unwrap();
            assert!((c - want).abs() < 1e-9 * want, "{edge:?} {u}: {c} {want}");
            assert!(sd < 1e-9 * c, "{sd}");
        }
        let high = LearnedLoadShift::new(4, 0.02, noise).unwrap();
        let (c, sd) = high.equivalent_c_at(size, Edge::PosX, 0.01).unwrap();
        let want = patch.equivalent_c_at(size, Edge::PosX, 0.01).unwrap();
        assert!(
            (c - want).abs() > 1e-3 * want && sd > 0.0,
            "{c} {want} {sd}"
        );
        let beyond = high.equivalent_c_at(size, Edge::PosX, 0.05).unwrap_err();
        assert!(beyond.to_string().contains("offset"), "{beyond}");
        assert!(high.equivalent_c_at(size, Edge::PosX, f64::NAN).is_err());
    }
}
