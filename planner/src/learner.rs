//! Online learning of the viscous model's parameters from observed pushes (paper section III-B).
//!
//! Two estimators:
//! - [`PaperLaw`]: the paper's update law, eqs. (9)-(11) as restated in the notes. One push, one
//!   step; it divides by `cos th_T - cos theta0` (eq. (10)), so it refuses pushes where that
//!   vanishes, and keeps no uncertainty.
//! - [`LogEkf`]: an iterated extended Kalman filter (recursive Gauss-Newton) on
//!   `(ln alpha1, ln alpha2)` over all pushes so far. Its measurement is the whole final pose
//!   (x AND y, so the chord length, and theta) and, when there is one, the mean pusher force.
//!   Without a force the kinematics fix only `ln c^2 = ln alpha2 - ln alpha1`; the filter then
//!   learns c alone and its covariance keeps the unobserved direction at the prior, so the
//!   uncertainty of c stays honest. Log parameters keep both dampings positive.

use serde::{Deserialize, Serialize};
use slp_hal::PlanarPose;
use slp_hal::math::wrap_angle;

use crate::coulomb::{CoulombPatch, Layout};
use crate::error::{PlannerError, finite, positive};
use crate::kalman::{NormalEquations, add_drift, damping};
use crate::push::{Push, PusherMotion, simulate};
use crate::viscous::Viscous;

/// An observed outcome of a push: the box's pose after it (from the camera) and, when the
/// robot can estimate it (joint efforts through the Jacobian, `J^T F = tau`), the mean pusher
/// force magnitude.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    /// The box's pose after the push.
    pub pose: PlanarPose,
    /// Mean pusher force magnitude over the push, N; `None` without a force estimate.
    pub mean_force_n: Option<f64>,
}

/// Measurement noise of the observations, one standard deviation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Noise {
    /// Of each position coordinate of the displacement over a push, metres (a camera's noise
    /// on the start and the end pose: sqrt 2 times the per-image noise).
    pub position_m: f64,
    /// Of the rotation over a push, radians.
    pub angle_rad: f64,
    /// Of the mean force, as a fraction of the force.
    pub force_rel: f64,
    /// Process noise added to each log-parameter per push: lets the estimate follow a model
    /// error that depends on the push (the viscous model is not the truth).
    pub drift_log: f64,
}

impl Default for Noise {
    /// A camera with 1 mm and 0.5 degree per image, a 10 % force estimate, 2 % drift.
    fn default() -> Self {
        Self {
            position_m: 1e-3 * std::f64::consts::SQRT_2,
            angle_rad: 0.5_f64.to_radians() * std::f64::consts::SQRT_2,
            force_rel: 0.1,
            drift_log: 0.02,
        }
    }
}

/// A parameter estimate with its uncertainty.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Estimate {
    /// `alpha1`, N s/m; `None` until a force has been observed (the kinematics do not fix it).
    pub alpha1: Option<f64>,
    /// `alpha2`, N m s/rad; `None` until a force has been observed.
    pub alpha2: Option<f64>,
    /// `c = sqrt(alpha2 / alpha1)`, metres.
    pub c_m: f64,
    /// One standard deviation of `c`, metres (first order in the log-covariance); `None` for an
    /// estimator without uncertainty.
    pub c_std_m: Option<f64>,
    /// Pushes used so far.
    pub pushes: usize,
}

/// The paper's update law, eqs. (9)-(11).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PaperLaw {
    /// The current guesses `a1`, `a2`.
    pub model: Viscous,
    /// Updates applied.
    pub pushes: usize,
    /// Whether a force has ever been observed (else the alphas are only known in ratio).
    pub force_seen: bool,
}

impl PaperLaw {
    /// Starts from guesses.
    #[must_use]
    pub const fn new(model: Viscous) -> Self {
        Self {
            model,
            pushes: 0,
            force_seen: false,
        }
    }

    /// One step of eqs. (9)-(11) for a [`PusherMotion::BodyNormal`] push.
    ///
    /// Without a force estimate `|F|` is the force the current model implies for the push's
    /// speed ([`Viscous::normal_push_force_n`]); then only `c` is meaningful. At `u = 0` there is
    /// no rotation information: only `a1` is updated, from the straight-line speed.
    ///
    /// # Errors
    /// [`PlannerError::IllConditioned`] for a push that is not a normal push, a vanishing
    /// `cos th_T - cos theta0` (eq. (10)) or an update that would make a damping non-positive
    /// (the parameters are then unchanged); input errors of [`Push::check`].
    pub fn update(&mut self, push: &Push, observed: &Observation) -> Result<(), PlannerError> {
        push.check()?;
        check_observation(observed)?;
        let PusherMotion::BodyNormal { speed_m_s } = push.motion else {
            return Err(PlannerError::IllConditioned {
                what: "the paper's law needs a normal push (force fixed in body axes)",
            });
        };
        let (a1, a2) = (self.model.alpha1, self.model.alpha2);
        let u = push.offset_m;
        let t = push.duration_s;
        let f = observed
            .mean_force_n
            .unwrap_or_else(|| self.model.normal_push_force_n(u, speed_m_s));
        // The edge's frame turned so the force is along +y, as eqs. (6)-(8) are written.
        let n = push.edge.inward_normal();
        let beta = (-n[0]).atan2(n[1]);
        let th0 = push.start.theta_rad + beta;
        let th_t = observed.pose.theta_rad + beta;
        let pred = self
            .model
            .force_controlled(push.start, push.edge, u, f, t)?;
        let th_hat = pred.theta_rad + beta;
        let (na1, na2) = if u.abs() < 1e-9 {
            let dist =
                (observed.pose.x_m - push.start.x_m).hypot(observed.pose.y_m - push.start.y_m);
            let k1 = dist / t;
            (f / k1, a2)
        } else {
            let m3 = u * f;
            let k2 = (th_t - th_hat) / t + m3 / a2; // eq. (9)
            let den = th_t.cos() - th0.cos();
            if den.abs() < 1e-6 {
                return Err(PlannerError::IllConditioned {
                    what: "eq. (10): cos th_T - cos theta0 vanishes",
                });
            }
            let k1 = (observed.pose.x_m - pred.x_m + a2 / (a1 * u) * (th_hat.cos() - th0.cos()))
                * k2
                / den; // eq. (10)
            (f / k1, f * u / k2) // eq. (11)
        };
        let model = Viscous::new(na1, na2).map_err(|_| PlannerError::IllConditioned {
            what: "eq. (11) gives a non-positive damping",
        })?;
        self.model = model;
        self.pushes += 1;
        self.force_seen |= observed.mean_force_n.is_some();
        Ok(())
    }

    /// The current estimate (no uncertainty).
    #[must_use]
    pub fn estimate(&self) -> Estimate {
        Estimate {
            alpha1: self.force_seen.then_some(self.model.alpha1),
            alpha2: self.force_seen.then_some(self.model.alpha2),
            c_m: self.model.c_m(),
            c_std_m: None,
            pushes: self.pushes,
        }
    }
}

/// How `c` varies with where the box is pushed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum CProfile {
    /// The paper's model: one `c` for every edge and offset.
    Constant,
    /// Beyond the paper: `alpha2` scaled per push by `(c_u(edge, u) / c_eq)^2`, the profile of
    /// a Coulomb box of the same footprint and the given pressure layout ([`CoulombPatch::equivalent_c_at`] over
    /// [`CoulombPatch::equivalent_c_m`]). A Coulomb box has no single `c` (on a square it runs
    /// from 0.76 to 1.07 times `c_eq` with the offset; on a 12 x 4 cm box pushed on its long
    /// face from 0.35 to 1.2): the geometry is known from the camera, so only the scale
    /// (`alpha2` at `c_eq`) is learned. Reported `c` is the one at `c_eq`'s reference. For a
    /// [`PusherMotion::WorldStraight`] push the profile is taken at the initial offset.
    CoulombShape(Layout),
}

impl CProfile {
    /// The factor on `alpha2` for `push`.
    ///
    /// # Errors
    /// A degenerate push, a failed Coulomb solve.
    pub fn gain(self, push: &Push) -> Result<f64, PlannerError> {
        match self {
            Self::Constant => Ok(1.0),
            Self::CoulombShape(layout) => {
                push.check()?;
                let patch = CoulombPatch::with_layout(
                    push.size.length_m,
                    push.size.width_m,
                    layout,
                    1.0,
                    1.0,
                )?;
                let cu = patch.equivalent_c_at(push.size, push.edge, push.offset_m)?;
                let r = cu / patch.equivalent_c_m();
                Ok(r * r)
            }
        }
    }
}

/// An iterated EKF on `x = (ln alpha1, ln alpha2)` with covariance `P`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LogEkf {
    /// `(ln alpha1, ln alpha2)`.
    pub x: [f64; 2],
    /// Covariance of `x`.
    pub p: [[f64; 2]; 2],
    /// Observation noise.
    pub noise: Noise,
    /// Updates applied.
    pub pushes: usize,
    /// Whether a force has ever been observed.
    pub force_seen: bool,
    /// How `c` varies over the pushes ([`CProfile::Constant`] from [`LogEkf::new`]).
    pub profile: CProfile,
}

/// Gauss-Newton iterations per update.
const IEKF_ITERATIONS: usize = 6;

/// Makes the `(ln alpha1, ln alpha2)` block of a prior covariance the one of independent
/// `ln alpha1` (its variance kept) and `ln c` with standard deviation `c_log_std`:
/// `ln alpha2 = ln alpha1 + 2 ln c`, so `Var(ln alpha2) = Var(ln alpha1) + 4 Var(ln c)` and
/// `Cov = Var(ln alpha1)`. Independent priors on the two dampings instead tie `c` to
/// `alpha1`: a force that corrects `alpha1` (a centred push says nothing about `alpha2`) then
/// moves `c` by half that correction (in logs). Measured in `slp run`: a prior `alpha1` 2.9
/// times too large (a guessed friction of 0.5 at 1 cm/s, against 0.35 at 2 cm/s) took a box's
/// `c` from 31.6 to 53.4 mm on one centred push, and its offset pushes then turned twice as far
/// as predicted. A non-finite or non-positive `c_log_std` leaves the block as it is.
fn c_prior<const N: usize>(p: &mut [[f64; N]; N], c_log_std: f64) {
    if !(c_log_std.is_finite() && c_log_std > 0.0) || N < 2 {
        return;
    }
    let v1 = p[0][0];
    p[0][1] = v1;
    p[1][0] = v1;
    p[1][1] = v1 + 4.0 * c_log_std * c_log_std;
}

impl LogEkf {
    /// Starts from a guess with a log-normal prior of standard deviation `prior_log_std` on each
    /// damping (e.g. 1.5: a factor of 4.5).
    ///
    /// # Errors
    /// A non-finite or non-positive prior std or noise.
    pub fn new(guess: Viscous, prior_log_std: f64, noise: Noise) -> Result<Self, PlannerError> {
        for (name, v) in [
            ("prior_log_std", prior_log_std),
            ("noise.position_m", noise.position_m),
            ("noise.angle_rad", noise.angle_rad),
            ("noise.force_rel", noise.force_rel),
        ] {
            positive(v, name)?;
        }
        finite(noise.drift_log, "noise.drift_log")?;
        let v = prior_log_std * prior_log_std;
        Ok(Self {
            x: [guess.alpha1.ln(), guess.alpha2.ln()],
            p: [[v, 0.0], [0.0, v]],
            noise,
            pushes: 0,
            force_seen: false,
            profile: CProfile::Constant,
        })
    }

    /// The same filter with another [`CProfile`].
    #[must_use]
    pub const fn with_profile(mut self, profile: CProfile) -> Self {
        self.profile = profile;
        self
    }

    /// The same filter with its prior on `ln c` (`(ln alpha2 - ln alpha1) / 2`) given its own
    /// standard deviation, independent of `ln alpha1`'s: `Var(ln alpha2) = Var(ln alpha1) +
    /// 4 c_log_std^2`, `Cov(ln alpha1, ln alpha2) = Var(ln alpha1)`. With independent priors on
    /// the two dampings a force that corrects `alpha1` moves `c` too. A non-finite or
    /// non-positive `c_log_std` leaves the prior as it is.
    #[must_use]
    pub fn with_c_prior(mut self, c_log_std: f64) -> Self {
        c_prior(&mut self.p, c_log_std);
        self
    }

    /// The viscous model at the current estimate (at the profile's reference).
    #[must_use]
    pub fn model(&self) -> Viscous {
        model_at(self.x, 1.0)
    }

    /// The viscous model the estimate gives for `push` (the profile applied).
    ///
    /// # Errors
    /// As [`CProfile::gain`].
    pub fn model_for(&self, push: &Push) -> Result<Viscous, PlannerError> {
        Ok(model_at(self.x, self.profile.gain(push)?))
    }

    /// The current estimate with the standard deviation of `c`.
    #[must_use]
    pub fn estimate(&self) -> Estimate {
        let m = self.model();
        // ln c = (x2 - x1) / 2.
        let var_ln_c = 0.25 * (self.p[0][0] + self.p[1][1] - 2.0 * self.p[0][1]);
        Estimate {
            alpha1: self.force_seen.then_some(m.alpha1),
            alpha2: self.force_seen.then_some(m.alpha2),
            c_m: m.c_m(),
            c_std_m: Some(m.c_m() * var_ln_c.max(0.0).sqrt()),
            pushes: self.pushes,
        }
    }

    /// The residuals `z - h(x)` and their standard deviations for one push (3 or 4 rows).
    fn residuals(
        x: [f64; 2],
        gain: f64,
        push: &Push,
        observed: &Observation,
        noise: &Noise,
    ) -> Result<([f64; 4], [f64; 4], usize), PlannerError> {
        let out = simulate(&model_at(x, gain), push)?;
        let mut r = [
            observed.pose.x_m - out.pose.x_m,
            observed.pose.y_m - out.pose.y_m,
            wrap_angle(observed.pose.theta_rad - out.pose.theta_rad),
            0.0,
        ];
        let mut s = [noise.position_m, noise.position_m, noise.angle_rad, 1.0];
        let mut rows = 3;
        if let Some(f) = observed.mean_force_n {
            // Log force: relative noise, and no scale problem between newtons and metres.
            r[3] = f.max(1e-12).ln() - out.mean_force_n.max(1e-12).ln();
            s[3] = noise.force_rel;
            rows = 4;
        }
        Ok((r, s, rows))
    }

    /// Predicted pose std for a push from the parameter covariance (first order).
    ///
    /// # Errors
    /// As [`simulate`].
    pub fn prediction_std(&self, push: &Push) -> Result<[f64; 3], PlannerError> {
        let h = jacobian(self.x, self.profile.gain(push)?, push)?;
        let mut out = [0.0; 3];
        for (i, o) in out.iter_mut().enumerate() {
            let hi = h[i];
            let var = hi[0] * (self.p[0][0] * hi[0] + self.p[0][1] * hi[1])
                + hi[1] * (self.p[1][0] * hi[0] + self.p[1][1] * hi[1]);
            *o = var.max(0.0).sqrt();
        }
        Ok(out)
    }

    /// One update with an observed push: Gauss-Newton on the MAP cost of the prior (the
    /// previous posterior) and this push, then the posterior covariance
    /// `(P^-1 + H^T R^-1 H)^-1`.
    ///
    /// # Errors
    /// Input errors; [`PlannerError::NoSolution`] when the model cannot predict the push.
    pub fn update(&mut self, push: &Push, observed: &Observation) -> Result<(), PlannerError> {
        push.check()?;
        check_observation(observed)?;
        // Process noise first: the model error depends on the push.
        let q = self.noise.drift_log * self.noise.drift_log;
        let mut p0 = self.p;
        add_drift(&mut p0, q, 2);
        let pinv = inv2(p0).ok_or(PlannerError::IllConditioned {
            what: "singular prior covariance",
        })?;
        let gain = self.profile.gain(push)?;
        let x0 = self.x;
        let mut x = x0;
        let mut info = pinv;
        for _ in 0..IEKF_ITERATIONS {
            let (r, s, rows) = Self::residuals(x, gain, push, observed, &self.noise)?;
            let h = jacobian_rows(x, gain, push, observed.mean_force_n.is_some())?;
            let mut ne = NormalEquations::at_prior(pinv, x, x0);
            for k in 0..rows {
                ne.add_row(&h[k], r[k], s[k]);
            }
            let NormalEquations { a, g } = ne;
            let ainv = inv2(a).ok_or(PlannerError::IllConditioned {
                what: "singular information matrix",
            })?;
            let step = [
                ainv[0][0] * g[0] + ainv[0][1] * g[1],
                ainv[1][0] * g[0] + ainv[1][1] * g[1],
            ];
            // Damped: a log step beyond 2 (a factor of 7) per iteration is the linearisation
            // talking, not the data.
            let len = step[0].hypot(step[1]);
            let k = damping(len, 2.0);
            x = [x[0] + k * step[0], x[1] + k * step[1]];
            info = a;
            if len < 1e-10 {
                break;
            }
        }
        let p = inv2(info).ok_or(PlannerError::IllConditioned {
            what: "singular posterior",
        })?;
        if !(x[0].is_finite() && x[1].is_finite()) {
            return Err(PlannerError::NoSolution {
                what: "estimator diverged",
            });
        }
        self.x = x;
        self.p = p;
        self.pushes += 1;
        self.force_seen |= observed.mean_force_n.is_some();
        Ok(())
    }
}

fn model_at(x: [f64; 2], gain: f64) -> Viscous {
    Viscous {
        alpha1: x[0].exp(),
        alpha2: x[1].exp() * gain,
    }
}

/// Jacobian of (x, y, theta, ln F) of the predicted outcome with respect to the log-parameters,
/// by central differences (the prediction is smooth in them).
fn jacobian_rows(
    x: [f64; 2],
    gain: f64,
    push: &Push,
    with_force: bool,
) -> Result<[[f64; 2]; 4], PlannerError> {
    let eps = 1e-6;
    let mut h = [[0.0; 2]; 4];
    for j in 0..2 {
        let mut xp = x;
        let mut xm = x;
        xp[j] += eps;
        xm[j] -= eps;
        let op = simulate(&model_at(xp, gain), push)?;
        let om = simulate(&model_at(xm, gain), push)?;
        h[0][j] = (op.pose.x_m - om.pose.x_m) / (2.0 * eps);
        h[1][j] = (op.pose.y_m - om.pose.y_m) / (2.0 * eps);
        h[2][j] = wrap_angle(op.pose.theta_rad - om.pose.theta_rad) / (2.0 * eps);
        if with_force {
            h[3][j] =
                (op.mean_force_n.max(1e-12).ln() - om.mean_force_n.max(1e-12).ln()) / (2.0 * eps);
        }
    }
    Ok(h)
}

fn jacobian(x: [f64; 2], gain: f64, push: &Push) -> Result<[[f64; 2]; 3], PlannerError> {
    let h = jacobian_rows(x, gain, push, false)?;
    Ok([h[0], h[1], h[2]])
}

fn inv2(a: [[f64; 2]; 2]) -> Option<[[f64; 2]; 2]> {
    let det = a[0][0] * a[1][1] - a[0][1] * a[1][0];
    if !(det.is_finite() && det.abs() > 1e-300) {
        return None;
    }
    Some([
        [a[1][1] / det, -a[0][1] / det],
        [-a[1][0] / det, a[0][0] / det],
    ])
}

pub(crate) fn check_observation(o: &Observation) -> Result<(), PlannerError> {
    if !o.pose.is_finite() {
        return Err(PlannerError::NotFinite {
            what: "observed pose",
        });
    }
    if let Some(f) = o.mean_force_n {
        finite(f, "observed force")?;
        if f <= 0.0 {
            return Err(PlannerError::BadParameter {
                name: "observed force",
                value: f,
                expected: "> 0",
            });
        }
    }
    Ok(())
}

/// The pusher's path as executed (or commanded): world points `points_m[k]` at time `k * dt_s`,
/// with the pusher-box friction coefficient. With it the learner explains an outcome by what
/// the pusher really did, not by the primitive it was meant to do: a pusher sent along a path
/// predicted with a wrong `c` does not follow the box, and with friction it drags it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PusherTrack {
    /// Pusher centre, world, m, from before the contact to the end of the push.
    pub points_m: Vec<[f64; 2]>,
    /// Time between points, s.
    pub dt_s: f64,
    /// Pusher-box friction coefficient.
    pub mu_pusher: f64,
    /// Pusher radius, m.
    pub radius_m: f64,
}

impl PusherTrack {
    /// `push`'s box moved by `law` with the pusher along this track, at pusher-box friction
    /// `mu_pusher` (the track's own, or one learned).
    ///
    /// # Errors
    /// As [`crate::simulate_pusher_path`].
    pub fn simulate<L: crate::QuasiStatic + ?Sized>(
        &self,
        law: &L,
        push: &Push,
        mu_pusher: f64,
    ) -> Result<crate::PushOutcome, PlannerError> {
        crate::push::simulate_pusher_path(
            law,
            push.start,
            push.size,
            push.edge,
            &self.points_m,
            self.dt_s,
            self.radius_m,
            mu_pusher,
        )
    }
}

/// Prior standard deviation of the centre-of-friction shift, m.
pub const SHIFT_PRIOR_STD_M: f64 = 0.01;

/// An iterated EKF on `x = (ln alpha1, ln alpha2, shift)` of a [`crate::ShiftedViscous`]:
/// [`LogEkf`] with the centre of friction's forward shift as a third state (prior 0 with
/// [`SHIFT_PRIOR_STD_M`]). A push's outcome is predicted along the primitive, or along the
/// pusher's executed track with friction when one is given ([`ShiftEkf::update_along`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ShiftEkf {
    /// `(ln alpha1, ln alpha2, shift_m)`.
    pub x: [f64; 3],
    /// Covariance of `x`.
    pub p: [[f64; 3]; 3],
    /// Observation noise.
    pub noise: Noise,
    /// Updates applied.
    pub pushes: usize,
    /// Whether a force has ever been observed.
    pub force_seen: bool,
    /// How `c` varies over the pushes.
    pub profile: CProfile,
    /// What the third state is.
    pub third: ThirdState,
}

/// The third state of a [`ShiftEkf`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ThirdState {
    /// The centre of friction's forward shift, m.
    Shift,
    /// `ln mu_p`, the effective pusher-box friction along the pusher's track (the shift is 0).
    /// It does not change a primitive's prediction (a pusher that follows the box exerts a
    /// normal force) but it decides how a box that does not follow the predicted path is
    /// dragged, so learning it keeps `c` from absorbing that.
    PusherFriction,
}

type M3 = nalgebra::Matrix3<f64>;
type V3 = nalgebra::Vector3<f64>;

impl ShiftEkf {
    /// Starts from a guess (shift 0) with a log-normal prior of `prior_log_std` per damping.
    ///
    /// # Errors
    /// As [`LogEkf::new`].
    pub fn new(guess: Viscous, prior_log_std: f64, noise: Noise) -> Result<Self, PlannerError> {
        let e = LogEkf::new(guess, prior_log_std, noise)?;
        let v = prior_log_std * prior_log_std;
        let s = SHIFT_PRIOR_STD_M * SHIFT_PRIOR_STD_M;
        Ok(Self {
            x: [e.x[0], e.x[1], 0.0],
            p: [[v, 0.0, 0.0], [0.0, v, 0.0], [0.0, 0.0, s]],
            noise,
            pushes: 0,
            force_seen: false,
            profile: CProfile::Constant,
            third: ThirdState::Shift,
        })
    }

    /// The filter with `ln mu_p` as its third state instead of the shift: prior `mu_p_guess`
    /// with a log standard deviation of 0.7.
    ///
    /// # Errors
    /// As [`LogEkf::new`], and a non-positive guess.
    pub fn with_pusher_friction(
        guess: Viscous,
        prior_log_std: f64,
        noise: Noise,
        mu_p_guess: f64,
    ) -> Result<Self, PlannerError> {
        finite(mu_p_guess, "pusher friction guess")?;
        if mu_p_guess <= 0.0 {
            return Err(PlannerError::BadParameter {
                name: "pusher friction guess",
                value: mu_p_guess,
                expected: "> 0",
            });
        }
        let mut e = Self::new(guess, prior_log_std, noise)?;
        e.x[2] = mu_p_guess.ln();
        e.p[2][2] = 0.49;
        e.third = ThirdState::PusherFriction;
        Ok(e)
    }

    /// The learned pusher-box friction ([`ThirdState::PusherFriction`] only).
    #[must_use]
    pub fn pusher_friction(&self) -> Option<f64> {
        (self.third == ThirdState::PusherFriction).then(|| self.x[2].exp())
    }

    /// The same filter with another [`CProfile`].
    #[must_use]
    pub const fn with_profile(mut self, profile: CProfile) -> Self {
        self.profile = profile;
        self
    }

    /// The same filter with its prior on `ln c` (`(ln alpha2 - ln alpha1) / 2`) given its own
    /// standard deviation, independent of `ln alpha1`'s: `Var(ln alpha2) = Var(ln alpha1) +
    /// 4 c_log_std^2`, `Cov(ln alpha1, ln alpha2) = Var(ln alpha1)`. With independent priors on
    /// the two dampings a force that corrects `alpha1` moves `c` too. A non-finite or
    /// non-positive `c_log_std` leaves the prior as it is.
    #[must_use]
    pub fn with_c_prior(mut self, c_log_std: f64) -> Self {
        c_prior(&mut self.p, c_log_std);
        self
    }

    /// The centred viscous part at the profile's reference.
    #[must_use]
    pub fn model(&self) -> Viscous {
        model_at([self.x[0], self.x[1]], 1.0)
    }

    /// The law for `push` (profile applied).
    ///
    /// # Errors
    /// As [`CProfile::gain`].
    pub fn law_for(&self, push: &Push) -> Result<crate::ShiftedViscous, PlannerError> {
        Ok(law_at(self.x, self.third, self.profile.gain(push)?))
    }

    /// The current estimate (`c` of the centred part) with its standard deviation.
    #[must_use]
    pub fn estimate(&self) -> Estimate {
        let m = self.model();
        let var_ln_c = 0.25 * (self.p[0][0] + self.p[1][1] - 2.0 * self.p[0][1]);
        Estimate {
            alpha1: self.force_seen.then_some(m.alpha1),
            alpha2: self.force_seen.then_some(m.alpha2),
            c_m: m.c_m(),
            c_std_m: Some(m.c_m() * var_ln_c.max(0.0).sqrt()),
            pushes: self.pushes,
        }
    }

    /// The centre-of-friction shift and its standard deviation, m.
    #[must_use]
    pub fn shift_m(&self) -> (f64, f64) {
        (self.x[2], self.p[2][2].max(0.0).sqrt())
    }

    fn outcome(
        &self,
        x: [f64; 3],
        gain: f64,
        push: &Push,
        track: Option<&PusherTrack>,
    ) -> Result<crate::PushOutcome, PlannerError> {
        let law = law_at(x, self.third, gain);
        match track {
            None => simulate(&law, push),
            Some(t) => t.simulate(
                &law,
                push,
                match self.third {
                    ThirdState::Shift => t.mu_pusher,
                    ThirdState::PusherFriction => x[2].exp(),
                },
            ),
        }
    }

    /// Predicted pose std for a push from the parameter covariance (first order).
    ///
    /// # Errors
    /// As [`simulate`].
    pub fn prediction_std(&self, push: &Push) -> Result<[f64; 3], PlannerError> {
        let gain = self.profile.gain(push)?;
        let (h, _) = self.jacobian(self.x, gain, push, None, false)?;
        let p = M3::from_fn(|i, j| self.p[i][j]);
        let mut out = [0.0; 3];
        for (i, o) in out.iter_mut().enumerate() {
            let hi = V3::new(h[i][0], h[i][1], h[i][2]);
            *o = (hi.transpose() * p * hi)[(0, 0)].max(0.0).sqrt();
        }
        Ok(out)
    }

    #[allow(clippy::type_complexity)]
    fn jacobian(
        &self,
        x: [f64; 3],
        gain: f64,
        push: &Push,
        track: Option<&PusherTrack>,
        with_force: bool,
    ) -> Result<([[f64; 3]; 4], crate::PushOutcome), PlannerError> {
        let eps = [1e-5, 1e-5, 1e-6];
        let mut h = [[0.0; 3]; 4];
        for j in 0..3 {
            let mut xp = x;
            let mut xm = x;
            xp[j] += eps[j];
            xm[j] -= eps[j];
            let op = self.outcome(xp, gain, push, track)?;
            let om = self.outcome(xm, gain, push, track)?;
            let d = 2.0 * eps[j];
            h[0][j] = (op.pose.x_m - om.pose.x_m) / d;
            h[1][j] = (op.pose.y_m - om.pose.y_m) / d;
            h[2][j] = wrap_angle(op.pose.theta_rad - om.pose.theta_rad) / d;
            if with_force {
                h[3][j] = (op.mean_force_n.max(1e-12).ln() - om.mean_force_n.max(1e-12).ln()) / d;
            }
        }
        Ok((h, self.outcome(x, gain, push, track)?))
    }

    /// One update with the outcome of the primitive `push` as planned.
    ///
    /// # Errors
    /// As [`LogEkf::update`].
    pub fn update(&mut self, push: &Push, observed: &Observation) -> Result<(), PlannerError> {
        self.update_inner(push, None, observed)
    }

    /// One update with the outcome of `push` executed by a pusher along `track` (the box's
    /// start is `push.start`).
    ///
    /// # Errors
    /// As [`LogEkf::update`], and a degenerate track.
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
        check_observation(observed)?;
        let q = self.noise.drift_log * self.noise.drift_log;
        // The dampings drift; the third state does not.
        let mut p = self.p;
        add_drift(&mut p, q, 2);
        let p0 = M3::from_fn(|i, j| p[i][j]);
        let pinv = p0.try_inverse().ok_or(PlannerError::IllConditioned {
            what: "singular prior covariance",
        })?;
        let gain = self.profile.gain(push)?;
        let with_force = observed.mean_force_n.is_some();
        let x0 = V3::new(self.x[0], self.x[1], self.x[2]);
        let mut x = x0;
        let mut info = pinv;
        for _ in 0..IEKF_ITERATIONS {
            let (h, out) = self.jacobian([x[0], x[1], x[2]], gain, push, track, with_force)?;
            let mut r = [
                observed.pose.x_m - out.pose.x_m,
                observed.pose.y_m - out.pose.y_m,
                wrap_angle(observed.pose.theta_rad - out.pose.theta_rad),
                0.0,
            ];
            let mut s = [
                self.noise.position_m,
                self.noise.position_m,
                self.noise.angle_rad,
                1.0,
            ];
            let mut rows = 3;
            if let Some(f) = observed.mean_force_n {
                r[3] = f.max(1e-12).ln() - out.mean_force_n.max(1e-12).ln();
                s[3] = self.noise.force_rel;
                rows = 4;
            }
            let mut ne = NormalEquations::at_prior(
                std::array::from_fn(|i| std::array::from_fn(|j| pinv[(i, j)])),
                [x[0], x[1], x[2]],
                [x0[0], x0[1], x0[2]],
            );
            for k in 0..rows {
                ne.add_row(&h[k], r[k], s[k]);
            }
            let a = M3::from_fn(|i, j| ne.a[i][j]);
            let g = V3::from(ne.g);
            let ainv = a.try_inverse().ok_or(PlannerError::IllConditioned {
                what: "singular information matrix",
            })?;
            let step = ainv * g;
            // Damped like LogEkf; the shift (metres) counts 100 times (1 cm as 1 in log).
            let w3 = match self.third {
                ThirdState::Shift => 100.0,
                ThirdState::PusherFriction => 1.0,
            };
            let len = step[0].hypot(step[1]).hypot(w3 * step[2]);
            let k = damping(len, 2.0);
            x += step * k;
            info = a;
            if len < 1e-10 {
                break;
            }
        }
        let p = info.try_inverse().ok_or(PlannerError::IllConditioned {
            what: "singular posterior",
        })?;
        if !x.iter().all(|v| v.is_finite()) {
            return Err(PlannerError::NoSolution {
                what: "estimator diverged",
            });
        }
        self.x = [x[0], x[1], x[2]];
        self.p = [
            [p[(0, 0)], p[(0, 1)], p[(0, 2)]],
            [p[(1, 0)], p[(1, 1)], p[(1, 2)]],
            [p[(2, 0)], p[(2, 1)], p[(2, 2)]],
        ];
        self.pushes += 1;
        self.force_seen |= with_force;
        Ok(())
    }
}

fn law_at(x: [f64; 3], third: ThirdState, gain: f64) -> crate::ShiftedViscous {
    crate::ShiftedViscous {
        viscous: model_at([x[0], x[1]], gain),
        shift_m: match third {
            ThirdState::Shift => x[2],
            ThirdState::PusherFriction => 0.0,
        },
    }
}
