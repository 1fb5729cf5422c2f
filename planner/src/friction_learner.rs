//! A push-motion model learned from a box's own pushes, with nothing taken from a simulator:
//! the box-table limit surface, the pusher-box friction, the centre of friction's shift under
//! the push's tipping moment and, where the data show one, a static offset of the centre of
//! friction.
//!
//! # The model ([`FrictionLaw`])
//! Quasi-static pushing on a convex limit surface (Goyal, Ruina and Papadopoulos; Lynch, Maekawa
//! and Tanie's ellipsoidal approximation): the table's friction wrench `(f, m)` about the
//! centre of friction lies on the surface `H(f, m) = (|f|^p + |m / c|^p)^(1/p) = 1` (forces in
//! units of the maximum friction force `mu m g`), and the box's twist about the centre of
//! friction is along `grad H`. `c` and `p - 1` may depend on the force's direction `psi` in body
//! axes, as `exp(a cos 2 psi)` and `exp(b cos 2 psi)`: a long box turns differently when pushed
//! along its length than across it. `p = 2` is the ellipsoid, whose kinematics are the viscous model
//! of [`crate::Viscous`] with `c^2 = alpha2 / alpha1` (so `c`, the ratio of the maximum moment to
//! the maximum force, is the paper's `c`); `p < 2` bends it toward the rhombus of a box on few
//! supports far apart (a box on two points has `|f| + |m| / r = 1`), `p > 2` toward a box whose
//! pressure is on a ring. The pusher's force lies in its friction cone `mu_p`: inside it the
//! contact sticks, on its edge it slides (the motion cone of Mason and Lynch), solved for any
//! pusher velocity, so a rollout along any pusher path ([`crate::simulate_pusher_path`]) works.
//!
//! A push at height `z_p` tips the box's weight forward: its centre of pressure moves along the
//! pusher's force by `z_p |f| / (m g)` (see [`crate::load_shift`]), i.e. by `L` times the force
//! in units of the maximum friction force, with `L = mu z_p`. Neither `mu`, `z_p` nor the mass is
//! known, so `L` is learned as one length. A box whose mass is off centre has its centre of
//! friction off centre at rest: a static offset `o`.
//!
//! # The learner ([`LearnedFriction`])
//! A batch fit over all of the box's pushes so far (at most a few dozen): Levenberg-Marquardt on
//! the end poses' residuals, each push rolled out along the pusher's track, with the priors as
//! pseudo-observations. Parameters `ln(c / c_ref)` (`c_ref` the uniform footprint's `c`),
//! `ln mu_p`, `L`, `ln(p - 1)`, `a`, `b` and, in the offset model only, `o`. Two nested models
//! are fitted (without and with the offset) and compared by their Laplace-approximated evidence:
//! the offset model is selected when it wins by [`OFFSET_EVIDENCE_MARGIN`], and predictions
//! average the two with those posterior odds ([`LearnedFriction::offset_weight`]). Standard
//! deviations
//! come from the fit's covariance (the inverse Gauss-Newton Hessian, inflated by the residuals'
//! reduced chi-square when that exceeds one).
//!
//! Priors (documented, not measured on any one box): `c` log std 0.5 about the uniform
//! footprint's; pusher friction median 0.3, log std 0.7; `L` 8 mm +- 8 mm; `p - 1` median 1 (the
//! ellipsoid), log std 0.5; `a` the uniform footprint's +- 0.3; `b` 0 +- 0.25; offset 0 +- a
//! tenth of the footprint's side. Observation noise: the
//! camera's ([`Noise`]) plus a model error of [`MODEL_ERROR_REL`] of the push's displacement and
//! rotation in quadrature.

use slp_hal::PlanarPose;
use slp_hal::math::wrap_angle;

use crate::coulomb::{CoulombPatch, brent, check_contact};
use crate::error::{PlannerError, finite, positive};
use crate::learner::{Estimate, Noise, Observation, PusherTrack, check_observation};
use crate::model::{MotionModel, Prediction};
use crate::push::{
    BoxSize, Contact, ContactMode, ContactSolution, Edge, Push, PushOutcome, PusherMotion,
    QuasiStatic, Twist, advance, rotate, simulate_pusher_path,
};
use crate::viscous::Viscous;

/// Fixed-point passes on the load-shifted centre of friction at most.
const SHIFT_PASSES: usize = 12;
/// Their tolerance on the centre of friction, m.
const SHIFT_TOL_M: f64 = 1e-9;

/// A convex limit surface about a centre of friction that follows the push (see the module
/// docs), as a [`QuasiStatic`] contact law. Forces are in units of the maximum friction force.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrictionLaw {
    /// Ratio of the maximum friction moment to the maximum friction force, m.
    pub c_m: f64,
    /// Exponent `p` of the limit surface (2: the ellipsoid).
    pub shape_p: f64,
    /// Anisotropy `a` of the moment capacity: `c` for a force at angle `psi` to body x is
    /// `c exp(a cos 2 psi)` (a long box resists turning differently when pushed along its
    /// length than across it).
    pub anisotropy: f64,
    /// Anisotropy `b` of the exponent: `p - 1` for a force at angle `psi` to body x is
    /// `(p - 1) exp(b cos 2 psi)` (a long box's moment capacity grows with the offset
    /// differently on its long and its short faces).
    pub shape_anisotropy: f64,
    /// Forward shift of the centre of friction at the maximum friction force, m (`mu z_p`).
    pub shift_m: f64,
    /// The centre of friction at rest, body axes, m.
    pub centre_m: [f64; 2],
}

impl FrictionLaw {
    /// # Errors
    /// A non-finite value, `c <= 0`, `p` outside `[1.05, 10]`, `|a| > 1`.
    pub fn new(
        c_m: f64,
        shape_p: f64,
        anisotropy: f64,
        shape_anisotropy: f64,
        shift_m: f64,
        centre_m: [f64; 2],
    ) -> Result<Self, PlannerError> {
        finite(shape_anisotropy, "exponent anisotropy")?;
        if shape_anisotropy.abs() > 2.0 {
            return Err(PlannerError::BadParameter {
                name: "exponent anisotropy",
                value: shape_anisotropy,
                expected: "in [-2, 2]",
            });
        }
        positive(c_m, "c")?;
        finite(shape_p, "limit surface exponent")?;
        finite(anisotropy, "anisotropy")?;
        if anisotropy.abs() > 1.0 {
            return Err(PlannerError::BadParameter {
                name: "anisotropy",
                value: anisotropy,
                expected: "in [-1, 1]",
            });
        }
        finite(shift_m, "centre-of-friction shift")?;
        finite(centre_m[0], "centre of friction x")?;
        finite(centre_m[1], "centre of friction y")?;
        if !(1.05..=10.0).contains(&shape_p) {
            return Err(PlannerError::BadParameter {
                name: "limit surface exponent",
                value: shape_p,
                expected: "in [1.05, 10]",
            });
        }
        Ok(Self {
            c_m,
            shape_p,
            anisotropy,
            shape_anisotropy,
            shift_m,
            centre_m,
        })
    }

    /// The ellipsoid about the box's centre, no shift: the viscous model of this `c`.
    ///
    /// # Errors
    /// As [`FrictionLaw::new`].
    pub fn ellipsoid(c_m: f64) -> Result<Self, PlannerError> {
        Self::new(c_m, 2.0, 0.0, 0.0, 0.0, [0.0, 0.0])
    }

    /// For a unit pusher force `d` at `q` (relative to the centre of friction): the twist
    /// direction about the centre of friction `(v, w)` (along `grad H` of the wrench), `g^p`
    /// and `p` (the force's scale onto the limit surface is `1 / H = (1 + g^p)^(-1/p)`).
    ///
    /// With `G = |f|^p + g^p`, `g = |m| / c(psi)`, `p = p(psi)` and `ln H = ln G / p`,
    /// `G grad ln H` at `|f| = 1` is `w = g^(p-1) sign(m) / c` and
    /// `v = d + psi_hat (-(p'/p^2) G ln G + g^p ln g p'/p - g^p c'/c)`, with
    /// `c'/c = -2 a sin 2 psi`, `p' = -2 b (p - 1) sin 2 psi`, `psi_hat` the unit vector a
    /// quarter turn from `d`.
    fn response(&self, q: [f64; 2], d: [f64; 2]) -> ([f64; 2], f64, f64, f64) {
        let m = q[0] * d[1] - q[1] * d[0];
        // cos 2 psi and sin 2 psi of d = (cos psi, sin psi).
        let (cos2, sin2) = (d[0] * d[0] - d[1] * d[1], 2.0 * d[0] * d[1]);
        let c = if self.anisotropy == 0.0 {
            self.c_m
        } else {
            self.c_m * (self.anisotropy * cos2).exp()
        };
        let dlnc = -2.0 * self.anisotropy * sin2;
        let g = m.abs() / c;
        let (p, dp) = if self.shape_anisotropy == 0.0 {
            (self.shape_p, 0.0)
        } else {
            let pm1 = (self.shape_p - 1.0) * (self.shape_anisotropy * cos2).exp();
            (
                (1.0 + pm1).clamp(1.05, 10.0),
                -2.0 * self.shape_anisotropy * pm1 * sin2,
            )
        };
        let gp1 = if p == 2.0 { g } else { g.powf(p - 1.0) };
        let gp = gp1 * g;
        let w = gp1 * m.signum() / c;
        let mut tangential = -gp * dlnc;
        if dp != 0.0 && g > 0.0 {
            let big = 1.0 + gp;
            tangential += -(dp / (p * p)) * big * big.ln() + gp * g.ln() * dp / p;
        }
        let v = [d[0] - tangential * d[1], d[1] + tangential * d[0]];
        (v, w, gp, p)
    }

    /// The contact solved about the centre of friction `pc`: twist about the body origin,
    /// force (limit-surface units), mode.
    ///
    /// `tau_guess` (the last solve's tangent-to-normal ratio of the force) starts a secant
    /// search for the sticking direction; without one, or when it fails, the cone's edges
    /// bracket it. Returns the ratio used with the solution.
    fn solve_at(
        &self,
        contact: &Contact,
        pc: [f64; 2],
        tau_guess: Option<f64>,
    ) -> Result<(ContactSolution, f64), PlannerError> {
        let n = contact.normal;
        let t = [n[1], -n[0]];
        let vp = contact.pusher_velocity_m_s;
        let vn = vp[0] * n[0] + vp[1] * n[1];
        if vn <= 0.0 {
            return Ok((ContactSolution::separating(), 0.0));
        }
        let q = [contact.point_m[0] - pc[0], contact.point_m[1] - pc[1]];
        // The force direction of tangent-to-normal ratio `tau` (the cone's edges at +-mu_p).
        let dir = |tau: f64| {
            let k = 1.0 / (1.0 + tau * tau).sqrt();
            [k * (n[0] + tau * t[0]), k * (n[1] + tau * t[1])]
        };
        // Velocity of the contact point for force direction `d` (up to scale).
        let contact_velocity = |d: [f64; 2]| {
            let (v, w, _, _) = self.response(q, d);
            [v[0] - w * q[1], v[1] + w * q[0]]
        };
        let vp2 = vp[0] * vp[0] + vp[1] * vp[1];
        // Sine of the angle from the contact's velocity to the pusher's.
        let mismatch = |tau: f64| {
            let u = contact_velocity(dir(tau));
            (u[0] * vp[1] - u[1] * vp[0]) / ((u[0] * u[0] + u[1] * u[1]) * vp2).sqrt()
        };
        let mu_p = contact.mu_pusher.max(0.0);
        let secant = if mu_p == 0.0 {
            None
        } else {
            tau_guess.and_then(|g| secant_root(&mismatch, g.clamp(-mu_p, mu_p)))
        };
        let (phi, sticking) = if mu_p == 0.0 {
            (0.0, false)
        } else if let Some(root) = secant {
            // Monotone mismatch: a root beyond the cone means sliding on that side's edge.
            if root.abs() <= mu_p {
                (root, true)
            } else {
                (mu_p.copysign(root), false)
            }
        } else {
            let edge = mu_p;
            let (lo, hi) = (mismatch(-edge), mismatch(edge));
            if lo * hi <= 0.0 {
                let root = brent(mismatch, -edge, edge, 1e-10).ok_or(PlannerError::NoSolution {
                    what: "friction law: the sticking force direction",
                })?;
                (root, true)
            } else {
                // The mismatch is monotone in the force's direction (a convex limit surface):
                // the root lies beyond the cone's edge nearer to it, where the contact slides.
                (if lo.abs() < hi.abs() { -edge } else { edge }, false)
            }
        };
        let d = dir(phi);
        let (v, w, gp, p) = self.response(q, d);
        let scale = (1.0 + gp).powf(-1.0 / p);
        let u = contact_velocity(d);
        let lambda = if sticking {
            (u[0] * vp[0] + u[1] * vp[1]) / (u[0] * u[0] + u[1] * u[1])
        } else {
            let un = u[0] * n[0] + u[1] * n[1];
            if un <= 0.0 {
                return Err(PlannerError::NoSolution {
                    what: "sliding contact jams (no normal motion)",
                });
            }
            vn / un
        };
        if !(lambda.is_finite() && lambda > 0.0) {
            if secant.is_some() {
                // The secant found the antiparallel direction: bracket instead.
                return self.solve_at(contact, pc, None);
            }
            return Err(PlannerError::NoSolution {
                what: "friction law: no forward motion at the contact",
            });
        }
        let (vx, vy, wz) = (lambda * v[0], lambda * v[1], lambda * w);
        Ok((
            ContactSolution {
                twist: Twist::new(vx + wz * pc[1], vy - wz * pc[0], wz),
                force_n: [scale * d[0], scale * d[1]],
                mode: if sticking {
                    ContactMode::Sticking
                } else {
                    ContactMode::Sliding
                },
            },
            phi,
        ))
    }
}

/// A root of `f` by secant steps from `x0`: `None` unless they settle (steps below 1e-12)
/// within 10 steps and `|x| < 10`.
fn secant_root(f: &impl Fn(f64) -> f64, x0: f64) -> Option<f64> {
    let (mut a, mut b) = (x0, x0 + 1e-6);
    let (mut fa, mut fb) = (f(a), f(b));
    for _ in 0..10 {
        if fb == 0.0 {
            return Some(b);
        }
        let slope = (fb - fa) / (b - a);
        if !(slope.is_finite() && slope != 0.0) {
            return None;
        }
        let c = b - fb / slope;
        if !(c.is_finite() && c.abs() < 10.0) {
            return None;
        }
        if (c - b).abs() < 1e-12 {
            return Some(c);
        }
        (a, fa) = (b, fb);
        b = c;
        fb = f(b);
    }
    None
}

impl FrictionLaw {
    /// The contact solved about the centre of friction the solution's own force puts it at: a
    /// fixed point, iterated from `guess` (or the shift of a force along the face's normal).
    fn solve_from(
        &self,
        contact: &Contact,
        guess: Option<([f64; 2], f64)>,
    ) -> Result<(ContactSolution, [f64; 2], f64), PlannerError> {
        check_contact(contact)?;
        let n = contact.normal;
        let mut pc = guess.map_or(
            [
                self.centre_m[0] + self.shift_m * n[0],
                self.centre_m[1] + self.shift_m * n[1],
            ],
            |g| g.0,
        );
        let (mut sol, mut tau) = self.solve_at(contact, pc, guess.map(|g| g.1))?;
        if self.shift_m == 0.0 || sol.mode == ContactMode::Separating {
            return Ok((sol, pc, tau));
        }
        for _ in 0..SHIFT_PASSES {
            let next = [
                self.centre_m[0] + self.shift_m * sol.force_n[0],
                self.centre_m[1] + self.shift_m * sol.force_n[1],
            ];
            let moved = (next[0] - pc[0]).hypot(next[1] - pc[1]);
            pc = next;
            (sol, tau) = self.solve_at(contact, pc, Some(tau))?;
            if moved < SHIFT_TOL_M {
                break;
            }
        }
        Ok((sol, pc, tau))
    }
}

impl QuasiStatic for FrictionLaw {
    /// The contact solved about the centre of friction its own force puts it at (see the
    /// module docs).
    fn solve_contact(&self, contact: &Contact) -> Result<ContactSolution, PlannerError> {
        self.solve_from(contact, None).map(|(s, _, _)| s)
    }
}

/// A [`FrictionLaw`] that starts each solve from the last solve's centre of friction and force
/// direction: along one rollout both move little between steps.
struct WarmLaw {
    law: FrictionLaw,
    /// The last solve's centre of friction and force ratio.
    last: std::cell::Cell<Option<([f64; 2], f64)>>,
}

impl QuasiStatic for WarmLaw {
    fn solve_contact(&self, contact: &Contact) -> Result<ContactSolution, PlannerError> {
        let (s, pc, tau) = self.law.solve_from(contact, self.last.get())?;
        if s.mode != ContactMode::Separating {
            self.last.set(Some((pc, tau)));
        }
        Ok(s)
    }
}

/// Relative model error added to the camera's noise in the fit: of the push's displacement
/// (position residuals) and of its rotation (heading residual).
pub const MODEL_ERROR_REL: f64 = 0.03;
/// The offset model is used when its log evidence exceeds the base model's by this much
/// (`ln 3`, "positive" evidence on Jeffreys' scale).
pub const OFFSET_EVIDENCE_MARGIN: f64 = 1.0986;
/// Prior of the pusher-box friction: median and log standard deviation.
pub const MU_PUSHER_PRIOR: (f64, f64) = (0.3, 0.7);
/// Prior of the load-shift length `L = mu z_p`: mean and standard deviation, m.
pub const SHIFT_PRIOR_M: (f64, f64) = (0.008, 0.008);
/// Prior log standard deviation of `c` about the uniform footprint's.
pub const C_LOG_STD: f64 = 0.5;
/// Prior of `ln(p - 1)`: mean (the ellipsoid) and standard deviation.
pub const SHAPE_PRIOR: (f64, f64) = (0.0, 0.5);
/// Prior standard deviation of the exponent's anisotropy (mean 0).
pub const SHAPE_ANISOTROPY_PRIOR_STD: f64 = 0.25;
/// Prior standard deviation of the anisotropy about the uniform footprint's.
pub const ANISOTROPY_PRIOR_STD: f64 = 0.3;
/// Prior standard deviation of the static offset, as a fraction of the footprint's side.
pub const OFFSET_PRIOR_REL: f64 = 0.1;
/// Segments of a pusher track at most; longer tracks are resampled (uniform in time).
pub const MAX_TRACK_SEGMENTS: usize = 40;
/// Levenberg-Marquardt iterations per fit at most.
const LM_ITERATIONS: usize = 12;
/// At most, from the last fit (one push more moves the optimum little; the next update goes on).
const LM_WARM_ITERATIONS: usize = 5;
/// Forward-difference steps of the parameters.
const FD_STEP: [f64; 8] = [1e-4, 1e-4, 1e-6, 1e-4, 1e-4, 1e-4, 1e-6, 1e-6];

/// Number of parameters of the base model (`ln c`, `ln mu_p`, `L`, `ln(p - 1)`, `a`).
const BASE: usize = 6;
/// With the static offset.
const FULL: usize = 8;

/// One push the learner has seen: the start, the box, the face, the pusher's track (resampled)
/// and the observed end.
#[derive(Debug, Clone, PartialEq)]
struct Sample {
    start: PlanarPose,
    size: BoxSize,
    edge: Edge,
    points_m: Vec<[f64; 2]>,
    dt_s: f64,
    radius_m: f64,
    end: PlanarPose,
    sigma: [f64; 3],
}

/// One fitted model: parameters, covariance, log evidence.
#[derive(Debug, Clone, PartialEq)]
struct Fit {
    dim: usize,
    x: [f64; FULL],
    cov: [[f64; FULL]; FULL],
    log_evidence: f64,
    chi2: f64,
    /// The objective at `x`: half the squared whitened residuals, priors included.
    cost: f64,
}

/// The learned parameters with one standard deviation each.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrictionEstimate {
    /// The limit surface's `c` (max moment over max force), m, and its std.
    pub c_m: (f64, f64),
    /// Pusher-box friction and its std.
    pub mu_pusher: (f64, f64),
    /// Load-shift length `L` at the maximum friction force, m, and its std.
    pub shift_m: (f64, f64),
    /// Limit surface exponent `p` and its std.
    pub shape_p: (f64, f64),
    /// Anisotropy `a` of `c` and its std.
    pub anisotropy: (f64, f64),
    /// Anisotropy `b` of the exponent and its std.
    pub shape_anisotropy: (f64, f64),
    /// Static centre-of-friction offset (body x, y), m, and their stds; `None` when the
    /// evidence does not select the offset model.
    pub offset_m: Option<([f64; 2], [f64; 2])>,
    /// Log evidence of the offset model minus the base model's (0 before any push).
    pub offset_log_bayes: f64,
    /// Pushes learned from.
    pub pushes: usize,
}

/// The learned limit-surface model of one box (see the module docs). `c` of a box of this size
/// is reported at the footprint given to [`LearnedFriction::for_box`].
#[derive(Debug, Clone, PartialEq)]
pub struct LearnedFriction {
    size: BoxSize,
    mass_guess_kg: f64,
    noise: Noise,
    samples: Vec<Sample>,
    base: Fit,
    offset: Fit,
}

/// The prior mean and standard deviation of the parameters for a box of `size`.
fn prior(size: BoxSize) -> ([f64; FULL], [f64; FULL]) {
    let a = footprint_reference(size).map_or(0.0, |r| r.1);
    (
        [
            0.0,
            MU_PUSHER_PRIOR.0.ln(),
            SHIFT_PRIOR_M.0,
            SHAPE_PRIOR.0,
            a,
            0.0,
            0.0,
            0.0,
        ],
        [
            C_LOG_STD,
            MU_PUSHER_PRIOR.1,
            SHIFT_PRIOR_M.1,
            SHAPE_PRIOR.1,
            ANISOTROPY_PRIOR_STD,
            SHAPE_ANISOTROPY_PRIOR_STD,
            OFFSET_PRIOR_REL * size.length_m,
            OFFSET_PRIOR_REL * size.width_m,
        ],
    )
}

/// The uniformly loaded footprint's `c` and anisotropy, the priors' reference: from its
/// equivalent `c` of pushes at a quarter of the half face on the x and the y faces
/// (`c_x = c e^a`, `c_y = c e^-a`).
fn footprint_reference(size: BoxSize) -> Result<(f64, f64), PlannerError> {
    let patch = CoulombPatch::uniform(size.length_m, size.width_m, 1.0, 1.0)?;
    let cx = patch.equivalent_c_at(size, Edge::PosX, 0.125 * size.width_m)?;
    let cy = patch.equivalent_c_at(size, Edge::PosY, 0.125 * size.length_m)?;
    Ok(((cx * cy).sqrt(), 0.5 * (cx / cy).ln()))
}

/// `c` of a uniformly loaded footprint (the prior's reference).
fn c_ref(size: BoxSize) -> Result<f64, PlannerError> {
    footprint_reference(size).map(|r| r.0)
}

impl Fit {
    fn at_prior(dim: usize, size: BoxSize) -> Self {
        let (mean, std) = prior(size);
        let mut cov = [[0.0; FULL]; FULL];
        for i in 0..dim {
            cov[i][i] = std[i] * std[i];
        }
        Self {
            dim,
            x: mean,
            cov,
            log_evidence: 0.0,
            chi2: 0.0,
            cost: 0.0,
        }
    }

    fn std(&self, i: usize) -> f64 {
        self.cov[i][i].max(0.0).sqrt()
    }
}

/// The law of parameters `x` for a box of `size` (`x[5..]` ignored below [`FULL`] dims).
fn law_of(x: &[f64; FULL], dim: usize, size: BoxSize) -> Result<FrictionLaw, PlannerError> {
    let centre = if dim == FULL {
        [x[6], x[7]]
    } else {
        [0.0, 0.0]
    };
    FrictionLaw::new(
        c_ref(size)? * x[0].exp(),
        (1.0 + x[3].exp()).clamp(1.05, 10.0),
        x[4].clamp(-1.0, 1.0),
        x[5].clamp(-2.0, 2.0),
        x[2],
        centre,
    )
}

/// The end pose of `s` under parameters `x`.
fn rollout(s: &Sample, x: &[f64; FULL], dim: usize) -> Result<PlanarPose, PlannerError> {
    let law = WarmLaw {
        law: law_of(x, dim, s.size)?,
        last: std::cell::Cell::new(None),
    };
    let out = simulate_pusher_path(
        &law,
        s.start,
        s.size,
        s.edge,
        &s.points_m,
        s.dt_s,
        s.radius_m,
        x[1].exp(),
    )?;
    Ok(out.pose)
}

/// Whitened residuals (observed minus predicted over sigma) of every sample, then the prior
/// rows; `Err` when a rollout fails at `x`.
fn residuals(
    samples: &[Sample],
    x: &[f64; FULL],
    dim: usize,
    size: BoxSize,
) -> Result<Vec<f64>, PlannerError> {
    let (mean, std) = prior(size);
    let mut r = Vec::with_capacity(3 * samples.len() + dim);
    for s in samples {
        let p = rollout(s, x, dim)?;
        r.push((s.end.x_m - p.x_m) / s.sigma[0]);
        r.push((s.end.y_m - p.y_m) / s.sigma[1]);
        r.push(wrap_angle(s.end.theta_rad - p.theta_rad) / s.sigma[2]);
    }
    for i in 0..dim {
        r.push((x[i] - mean[i]) / std[i]);
    }
    Ok(r)
}

fn sum_sq(r: &[f64]) -> f64 {
    r.iter().map(|v| v * v).sum()
}

/// Solves `a z = b` (symmetric positive definite, `dim x dim`) by Cholesky; also returns
/// `ln det a`. `None` when `a` is not positive definite.
fn cholesky_solve(
    a: &[[f64; FULL]; FULL],
    b: &[f64; FULL],
    dim: usize,
) -> Option<([f64; FULL], f64)> {
    let mut l = [[0.0; FULL]; FULL];
    let mut log_det = 0.0;
    for i in 0..dim {
        for j in 0..=i {
            let s = a[i][j] - (0..j).map(|k| l[i][k] * l[j][k]).sum::<f64>();
            if i == j {
                if !(s > 0.0 && s.is_finite()) {
                    return None;
                }
                l[i][i] = s.sqrt();
                log_det += 2.0 * l[i][i].ln();
            } else {
                l[i][j] = s / l[j][j];
            }
        }
    }
    let mut y = [0.0; FULL];
    for i in 0..dim {
        let mut s = b[i];
        for k in 0..i {
            s -= l[i][k] * y[k];
        }
        y[i] = s / l[i][i];
    }
    let mut z = [0.0; FULL];
    for i in (0..dim).rev() {
        let mut s = y[i];
        for k in i + 1..dim {
            s -= l[k][i] * z[k];
        }
        z[i] = s / l[i][i];
    }
    Some((z, log_det))
}

/// `J^T J` and `J^T r` of the whitened residuals at `x` (forward differences).
#[allow(clippy::type_complexity)]
fn normal_equations(
    samples: &[Sample],
    x: &[f64; FULL],
    dim: usize,
    size: BoxSize,
    r0: &[f64],
) -> Result<([[f64; FULL]; FULL], [f64; FULL]), PlannerError> {
    let mut jac: Vec<Vec<f64>> = Vec::with_capacity(dim);
    for i in 0..dim {
        let mut xp = *x;
        xp[i] += FD_STEP[i];
        let ri = residuals(samples, &xp, dim, size)?;
        jac.push(
            ri.iter()
                .zip(r0)
                .map(|(a, b)| (a - b) / FD_STEP[i])
                .collect(),
        );
    }
    let mut a = [[0.0; FULL]; FULL];
    let mut g = [0.0; FULL];
    for i in 0..dim {
        for j in 0..=i {
            let s: f64 = jac[i].iter().zip(&jac[j]).map(|(p, q)| p * q).sum();
            a[i][j] = s;
            a[j][i] = s;
        }
        g[i] = jac[i].iter().zip(r0).map(|(p, q)| p * q).sum();
    }
    Ok((a, g))
}

/// Levenberg-Marquardt from `start`; the fit with its Laplace evidence.
fn fit(
    samples: &[Sample],
    start: &Fit,
    size: BoxSize,
    iterations: usize,
) -> Result<Fit, PlannerError> {
    let dim = start.dim;
    let mut x = start.x;
    let mut r = match residuals(samples, &x, dim, size) {
        Ok(r) => r,
        Err(_) => {
            // The warm start cannot roll a push out: start again from the prior.
            x = prior(size).0;
            residuals(samples, &x, dim, size)?
        }
    };
    let mut cost = sum_sq(&r);
    let mut lambda = 1e-3;
    let (mut a, mut g) = normal_equations(samples, &x, dim, size, &r)?;
    for _ in 0..iterations {
        let mut accepted = false;
        let mut small = false;
        for _ in 0..8 {
            let mut damped = a;
            for i in 0..dim {
                damped[i][i] += lambda * a[i][i].max(1e-9);
            }
            let minus_g = std::array::from_fn(|i| if i < dim { -g[i] } else { 0.0 });
            let Some((step, _)) = cholesky_solve(&damped, &minus_g, dim) else {
                lambda *= 10.0;
                continue;
            };
            let mut xn = x;
            for i in 0..dim {
                // A step beyond a factor of e in a log-parameter or 2 cm is the linearisation.
                let bound = match i {
                    2 => 0.02,
                    4 | 5 => 0.3,
                    i if i >= BASE => 0.02,
                    _ => 1.0,
                };
                xn[i] += step[i].clamp(-bound, bound);
            }
            if let Ok(rn) = residuals(samples, &xn, dim, size) {
                let cn = sum_sq(&rn);
                if cn < cost {
                    small = cost - cn < 1e-4 * cost.max(1.0);
                    x = xn;
                    r = rn;
                    cost = cn;
                    lambda = (lambda / 3.0).max(1e-7);
                    accepted = true;
                    break;
                }
            }
            lambda *= 4.0;
        }
        if !accepted {
            break;
        }
        (a, g) = normal_equations(samples, &x, dim, size, &r)?;
        if small {
            break;
        }
    }
    let zero = [0.0; FULL];
    let (_, log_det_h) = cholesky_solve(&a, &zero, dim).ok_or(PlannerError::IllConditioned {
        what: "friction learner: singular information matrix",
    })?;
    let mut cov = [[0.0; FULL]; FULL];
    for j in 0..dim {
        let e = std::array::from_fn(|i| if i == j { 1.0 } else { 0.0 });
        let (col, _) = cholesky_solve(&a, &e, dim).ok_or(PlannerError::IllConditioned {
            what: "friction learner: singular information matrix",
        })?;
        for (row, v) in cov.iter_mut().zip(col).take(dim) {
            row[j] = v;
        }
    }
    let (_, std) = prior(size);
    let log_det_prior: f64 = (0..dim).map(|i| -2.0 * std[i].ln()).sum();
    let rows = 3 * samples.len();
    let chi2: f64 = r[..rows].iter().map(|v| v * v).sum();
    // The data's residuals beyond their noise mean a model error: widen the covariance.
    let dof = rows.saturating_sub(dim).max(1) as f64;
    let inflate = (chi2 / dof).max(1.0);
    for row in cov.iter_mut().take(dim) {
        for v in row.iter_mut().take(dim) {
            *v *= inflate;
        }
    }
    Ok(Fit {
        dim,
        x,
        cov,
        log_evidence: -0.5 * cost + 0.5 * log_det_prior - 0.5 * log_det_h,
        chi2,
        cost: 0.5 * cost,
    })
}

/// The track from just before the pusher first reaches the box at `start` (the box rests until
/// then), resampled to at most [`MAX_TRACK_SEGMENTS`] segments, uniform in time; the new step.
fn prepare_track(start: PlanarPose, size: BoxSize, track: &PusherTrack) -> (Vec<[f64; 2]>, f64) {
    let (hx, hy) = (0.5 * size.length_m, 0.5 * size.width_m);
    let reach = track.radius_m + 5e-4;
    let first = track
        .points_m
        .iter()
        .position(|q| {
            let b = start.inverse_transform_point(*q);
            let ex = (b[0].abs() - hx).max(0.0);
            let ey = (b[1].abs() - hy).max(0.0);
            ex.hypot(ey) <= reach
        })
        .unwrap_or(0)
        .saturating_sub(1)
        .min(track.points_m.len() - 2);
    resample(&track.points_m[first..], track.dt_s)
}

/// `points_m` resampled to at most [`MAX_TRACK_SEGMENTS`] segments, uniform in time; the new
/// step.
fn resample(points_m: &[[f64; 2]], dt_s: f64) -> (Vec<[f64; 2]>, f64) {
    let segments = points_m.len() - 1;
    if segments <= MAX_TRACK_SEGMENTS {
        return (points_m.to_vec(), dt_s);
    }
    let k = MAX_TRACK_SEGMENTS;
    let out = (0..=k)
        .map(|j| {
            let s = j as f64 * segments as f64 / k as f64;
            let i = (s.floor() as usize).min(segments - 1);
            let f = s - i as f64;
            let (a, b) = (points_m[i], points_m[i + 1]);
            [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])]
        })
        .collect();
    (out, dt_s * segments as f64 / k as f64)
}

/// Checks a track (the learner's own check, so that a bad one leaves the model unchanged).
fn check_track(track: &PusherTrack) -> Result<(), PlannerError> {
    if track.points_m.len() < 2 {
        return Err(PlannerError::BadParameter {
            name: "pusher track points",
            value: track.points_m.len() as f64,
            expected: ">= 2",
        });
    }
    if track
        .points_m
        .iter()
        .any(|p| !(p[0].is_finite() && p[1].is_finite()))
    {
        return Err(PlannerError::NotFinite {
            what: "pusher track",
        });
    }
    positive(track.dt_s, "track dt_s")?;
    positive(track.radius_m, "track radius")?;
    Ok(())
}

/// Samples of a primitive's pusher path, as [`crate::pusher_path`] takes them.
const PRIMITIVE_SAMPLES: usize = 41;

impl LearnedFriction {
    /// A learner for a box of footprint `size` (the camera's), at its priors. `mass_guess_kg`
    /// only scales the viscous model handed to the planner ([`LearnedFriction::viscous`]); the
    /// kinematics do not depend on it.
    ///
    /// # Errors
    /// A degenerate size, a non-positive mass, a non-positive or non-finite noise.
    pub fn for_box(size: BoxSize, mass_guess_kg: f64, noise: Noise) -> Result<Self, PlannerError> {
        size.check()?;
        positive(mass_guess_kg, "mass")?;
        positive(noise.position_m, "position noise")?;
        positive(noise.angle_rad, "angle noise")?;
        Ok(Self {
            size,
            mass_guess_kg,
            noise,
            samples: Vec::new(),
            base: Fit::at_prior(BASE, size),
            offset: Fit::at_prior(FULL, size),
        })
    }

    /// The offset model's posterior probability: its evidence against the base model's with
    /// prior odds `exp(-OFFSET_EVIDENCE_MARGIN)` (so it is selected, over one half, exactly when
    /// it wins by the margin).
    #[must_use]
    pub fn offset_weight(&self) -> f64 {
        if self.samples.is_empty() {
            return 0.0;
        }
        let z = self.offset.log_evidence - self.base.log_evidence - OFFSET_EVIDENCE_MARGIN;
        1.0 / (1.0 + (-z).exp())
    }

    /// Whether the evidence selects the offset model.
    #[must_use]
    pub fn offset_selected(&self) -> bool {
        !self.samples.is_empty()
            && self.offset.log_evidence - self.base.log_evidence > OFFSET_EVIDENCE_MARGIN
    }

    fn chosen(&self) -> &Fit {
        if self.offset_selected() {
            &self.offset
        } else {
            &self.base
        }
    }

    /// Pushes learned from.
    #[must_use]
    pub fn pushes(&self) -> usize {
        self.samples.len()
    }

    /// The learned parameters and their standard deviations.
    ///
    /// # Errors
    /// A degenerate footprint (never for a learner made by [`LearnedFriction::for_box`]).
    pub fn parameters(&self) -> Result<FrictionEstimate, PlannerError> {
        let f = self.chosen();
        let c0 = c_ref(self.size)?;
        let c = c0 * f.x[0].exp();
        let mu = f.x[1].exp();
        let p1 = f.x[3].exp();
        Ok(FrictionEstimate {
            c_m: (c, c * f.std(0)),
            mu_pusher: (mu, mu * f.std(1)),
            shift_m: (f.x[2], f.std(2)),
            shape_p: (1.0 + p1, p1 * f.std(3)),
            anisotropy: (f.x[4], f.std(4)),
            shape_anisotropy: (f.x[5], f.std(5)),
            offset_m: (f.dim == FULL).then(|| ([f.x[6], f.x[7]], [f.std(6), f.std(7)])),
            offset_log_bayes: if self.samples.is_empty() {
                0.0
            } else {
                self.offset.log_evidence - self.base.log_evidence
            },
            pushes: self.samples.len(),
        })
    }

    /// The contact law at the estimate for a box of `size`.
    ///
    /// # Errors
    /// A degenerate size.
    pub fn law(&self, size: BoxSize) -> Result<FrictionLaw, PlannerError> {
        let f = self.chosen();
        law_of(&f.x, f.dim, size)
    }

    /// The viscous `c` the learned model is equivalent to for a frictionless normal push at
    /// `offset_m` on `edge` of a `size` box: `c^2 = u v / w` of its contact solve at the push's
    /// start (as [`crate::CoulombPatch::equivalent_c_at`]; the base model's fit, the offset
    /// left out, as a planner's symmetric model has none).
    ///
    /// # Errors
    /// A degenerate size, an offset beyond the edge or not finite, a failed solve.
    pub fn equivalent_c_at(
        &self,
        size: BoxSize,
        edge: Edge,
        offset_m: f64,
    ) -> Result<f64, PlannerError> {
        let law = law_of(&self.base.x, BASE, size)?;
        crate::coulomb::equivalent_c_of(&law, size, edge, offset_m)
    }

    /// As [`LearnedFriction::equivalent_c_at`] with the offset model when the evidence selects
    /// it (an offset centre of friction changes how a push turns the box); for the planner's
    /// per-primitive models. A push the selected law turns against its lever arm has no
    /// viscous equivalent (an error).
    ///
    /// # Errors
    /// As [`LearnedFriction::equivalent_c_at`].
    pub fn planning_c_at(
        &self,
        size: BoxSize,
        edge: Edge,
        offset_m: f64,
    ) -> Result<f64, PlannerError> {
        let f = self.chosen();
        let law = law_of(&f.x, f.dim, size)?;
        crate::coulomb::equivalent_c_of(&law, size, edge, offset_m)
    }

    /// The viscous `c` of the planner's frozen model: the geometric mean of
    /// [`LearnedFriction::equivalent_c_at`] on an x and a y face at a quarter of the half face.
    ///
    /// # Errors
    /// As [`LearnedFriction::equivalent_c_at`].
    pub fn viscous_c(&self) -> Result<f64, PlannerError> {
        let s = self.size;
        let cx = self.equivalent_c_at(s, Edge::PosX, 0.125 * s.width_m)?;
        let cy = self.equivalent_c_at(s, Edge::PosY, 0.125 * s.length_m)?;
        Ok((cx * cy).sqrt())
    }

    /// The viscous model the fit is equivalent to for the planner's search: `c` from
    /// [`LearnedFriction::viscous_c`], `alpha1` from the guessed mass at friction 0.5 and 1 cm/s
    /// (the kinematics do not depend on it).
    #[must_use]
    pub fn viscous(&self) -> Viscous {
        let c = self
            .viscous_c()
            .or_else(|_| self.parameters().map(|p| p.c_m.0))
            .unwrap_or(0.03)
            .clamp(1e-4, 1.0);
        let alpha1 = 0.5 * self.mass_guess_kg * crate::model::G_M_S2 / 0.01;
        Viscous {
            alpha1,
            alpha2: alpha1 * c * c,
        }
    }

    /// The pusher's track of a primitive: the one of [`crate::pusher_path`] under the equivalent
    /// viscous model (what the executor commands the arm along), or the straight line of a
    /// [`PusherMotion::WorldStraight`] push.
    fn primitive_track(&self, push: &Push) -> Result<PusherTrack, PlannerError> {
        push.check()?;
        let r = push.pusher_radius_m.max(1e-4);
        let n = push.edge.inward_normal();
        let c = push.edge.contact_point(push.size, push.offset_m);
        let samples = PRIMITIVE_SAMPLES;
        let dt_s = push.duration_s / (samples - 1) as f64;
        let points_m = match push.motion {
            PusherMotion::BodyNormal { speed_m_s } => {
                let q = [c[0] - r * n[0], c[1] - r * n[1]];
                let v = self.viscous();
                let twist = crate::viscous::NormalPush::from_c(v.c_m(), push.offset_m, speed_m_s)
                    .twist(push.edge);
                (0..samples)
                    .map(|k| advance(push.start, twist, k as f64 * dt_s).transform_point(q))
                    .collect()
            }
            PusherMotion::WorldStraight { velocity_m_s, .. } => {
                let c0 = push.start.transform_point(c);
                let n0 = rotate(push.start.theta_rad, n);
                let q0 = [c0[0] - r * n0[0], c0[1] - r * n0[1]];
                (0..samples)
                    .map(|k| {
                        let t = k as f64 * dt_s;
                        [q0[0] + velocity_m_s[0] * t, q0[1] + velocity_m_s[1] * t]
                    })
                    .collect()
            }
        };
        Ok(PusherTrack {
            points_m,
            dt_s,
            mu_pusher: 0.0,
            radius_m: r,
        })
    }

    /// The outcome of `push` with the pusher along `track` at the estimate (the learned pusher
    /// friction, not the track's `mu_pusher`), and the end pose's standard deviation from the
    /// parameters' covariance (first order, forward differences).
    ///
    /// # Errors
    /// [`Push::check`]'s, a degenerate track, a failed rollout.
    pub fn predict_along(
        &self,
        push: &Push,
        track: &PusherTrack,
    ) -> Result<Prediction, PlannerError> {
        push.check()?;
        check_track(track)?;
        let (points_m, dt_s) = prepare_track(push.start, push.size, track);
        let s = Sample {
            start: push.start,
            size: push.size,
            edge: push.edge,
            points_m,
            dt_s,
            radius_m: track.radius_m,
            end: push.start,
            sigma: [1.0; 3],
        };
        // Both models, averaged with their posterior probabilities (model averaging: the
        // offset model's weight grows with its evidence, no jump when it is selected).
        let w1 = self.offset_weight();
        let mut parts: Vec<(f64, PushOutcome, [f64; 3])> = Vec::with_capacity(2);
        for (w, f) in [(1.0 - w1, &self.base), (w1, &self.offset)] {
            if w < 1e-3 {
                continue;
            }
            let law = WarmLaw {
                law: law_of(&f.x, f.dim, push.size)?,
                last: std::cell::Cell::new(None),
            };
            let outcome: PushOutcome = simulate_pusher_path(
                &law,
                s.start,
                s.size,
                s.edge,
                &s.points_m,
                s.dt_s,
                s.radius_m,
                f.x[1].exp(),
            )?;
            let p0 = outcome.pose;
            let mut jac = [[0.0; FULL]; 3];
            for i in 0..f.dim {
                let mut x = f.x;
                x[i] += FD_STEP[i];
                let p = rollout(&s, &x, f.dim)?;
                jac[0][i] = (p.x_m - p0.x_m) / FD_STEP[i];
                jac[1][i] = (p.y_m - p0.y_m) / FD_STEP[i];
                jac[2][i] = wrap_angle(p.theta_rad - p0.theta_rad) / FD_STEP[i];
            }
            let var = std::array::from_fn(|k| {
                let mut v = 0.0;
                for i in 0..f.dim {
                    for j in 0..f.dim {
                        v += jac[k][i] * f.cov[i][j] * jac[k][j];
                    }
                }
                v.max(0.0)
            });
            parts.push((w, outcome, var));
        }
        let total: f64 = parts.iter().map(|p| p.0).sum();
        let (_, first, _) = parts[0];
        let mut mean = [0.0; 3];
        let mut outcome = first;
        outcome.mean_force_n = 0.0;
        outcome.contact_time_s = 0.0;
        for (w, o, _) in &parts {
            let w = w / total;
            mean[0] += w * o.pose.x_m;
            mean[1] += w * o.pose.y_m;
            mean[2] += w * wrap_angle(o.pose.theta_rad - first.pose.theta_rad);
            outcome.mean_force_n += w * o.mean_force_n;
            outcome.contact_time_s += w * o.contact_time_s;
        }
        outcome.pose = PlanarPose::new(mean[0], mean[1], first.pose.theta_rad + mean[2]);
        // The mixture's variance: each model's plus its spread about the mean.
        let pose_std = std::array::from_fn(|k| {
            let mut v = 0.0;
            for (w, o, var) in &parts {
                let d = match k {
                    0 => o.pose.x_m - outcome.pose.x_m,
                    1 => o.pose.y_m - outcome.pose.y_m,
                    _ => wrap_angle(o.pose.theta_rad - outcome.pose.theta_rad),
                };
                v += w / total * (var[k] + d * d);
            }
            f64::sqrt(v)
        });
        Ok(Prediction {
            outcome,
            pose_std: Some(pose_std),
        })
    }

    /// Learns from the outcome of `push` executed by a pusher along `track` (the box's start is
    /// `push.start`): refits both models over every push so far. On error the model is
    /// unchanged.
    ///
    /// # Errors
    /// [`Push::check`]'s, a degenerate track, a non-finite observation, a fit that fails.
    pub fn update_along(
        &mut self,
        push: &Push,
        track: &PusherTrack,
        observed: &Observation,
    ) -> Result<(), PlannerError> {
        push.check()?;
        check_track(track)?;
        check_observation(observed)?;
        let (points_m, dt_s) = prepare_track(push.start, push.size, track);
        let disp = (observed.pose.x_m - push.start.x_m).hypot(observed.pose.y_m - push.start.y_m);
        let turn = wrap_angle(observed.pose.theta_rad - push.start.theta_rad).abs();
        let sp = self.noise.position_m.hypot(MODEL_ERROR_REL * disp);
        let sa = self.noise.angle_rad.hypot(MODEL_ERROR_REL * turn);
        let mut samples = self.samples.clone();
        samples.push(Sample {
            start: push.start,
            size: push.size,
            edge: push.edge,
            points_m,
            dt_s,
            radius_m: track.radius_m,
            end: observed.pose,
            sigma: [sp, sp, sa],
        });
        let first = self.samples.is_empty();
        let base_iterations = if first {
            LM_ITERATIONS
        } else {
            LM_WARM_ITERATIONS
        };
        let base = fit(&samples, &self.base, self.size, base_iterations)?;
        // The offset model from its last fit, and also from the base fit without an offset
        // while the pushes are few or when the last fit has stalled above the base model's
        // cost (the models are nested: the offset model's optimum is never worse); the better
        // of the two (the offset trades against the shift and the shape).
        let b = if first {
            Err(PlannerError::Unsupported {
                what: "no last fit",
            })
        } else {
            fit(&samples, &self.offset, self.size, LM_WARM_ITERATIONS)
        };
        let stalled = b
            .as_ref()
            .map_or(true, |b| b.cost > base.cost * (1.0 + 1e-6) + 1e-9);
        let a = if samples.len() <= 4 || stalled {
            let mut from_base = Fit::at_prior(FULL, self.size);
            from_base.x[..BASE].copy_from_slice(&base.x[..BASE]);
            fit(&samples, &from_base, self.size, LM_ITERATIONS)
        } else {
            Err(PlannerError::Unsupported {
                what: "no restart needed",
            })
        };
        let offset = match (a, b) {
            (Ok(a), Ok(b)) => {
                if a.cost <= b.cost {
                    a
                } else {
                    b
                }
            }
            (Ok(a), Err(_)) => a,
            (Err(_), Ok(b)) => b,
            (Err(e), Err(_)) => return Err(e),
        };
        self.samples = samples;
        self.base = base;
        self.offset = offset;
        Ok(())
    }

    /// The residual chi-square of the chosen fit over the pushes' noise (camera plus model
    /// error), for diagnosis.
    #[must_use]
    pub fn chi2(&self) -> f64 {
        self.chosen().chi2
    }
}

impl MotionModel for LearnedFriction {
    /// The primitive executed along the pusher path the executor commands for it (see
    /// [`LearnedFriction::predict_along`]).
    fn predict(&self, push: &Push) -> Result<Prediction, PlannerError> {
        let track = self.primitive_track(push)?;
        self.predict_along(push, &track)
    }

    /// Learns from the primitive executed along the pusher path the executor commands for it
    /// (see [`LearnedFriction::update_along`] for the executed track).
    fn update(&mut self, push: &Push, observed: &Observation) -> Result<(), PlannerError> {
        let track = self.primitive_track(push)?;
        self.update_along(push, &track, observed)
    }
}

impl LearnedFriction {
    /// The estimate in the viscous vocabulary of [`Estimate`]: `c` and its std; no dampings
    /// (no force is used).
    #[must_use]
    pub fn estimate(&self) -> Estimate {
        let (c, c_std) = self.parameters().map_or((0.0, 0.0), |p| p.c_m);
        Estimate {
            alpha1: None,
            alpha2: None,
            c_m: c,
            c_std_m: Some(c_std),
            pushes: self.samples.len(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn contact(point: [f64; 2], normal: [f64; 2], v: [f64; 2], mu: f64) -> Contact {
        Contact {
            point_m: point,
            normal,
            pusher_velocity_m_s: v,
            mu_pusher: mu,
        }
    }

    /// The ellipsoid without shift is the viscous model of the same `c`, sticking and sliding.
    #[test]
    fn the_ellipsoid_is_the_viscous_model() {
        let c = 0.025;
        let law = FrictionLaw::ellipsoid(c).unwrap();
        let visc = Viscous::new(2.0, 2.0 * c * c).unwrap();
        for (v, mu) in [
            ([0.0, 0.02], 0.0),
            ([0.0, 0.02], 0.3),
            ([0.006, 0.02], 0.5),
            ([-0.01, 0.02], 0.1),
        ] {
            let ct = contact([0.018, -0.03], [0.0, 1.0], v, mu);
            let a = law.solve_contact(&ct).unwrap();
            let b = visc.solve_contact(&ct).unwrap();
            assert_eq!(a.mode, b.mode, "{v:?} {mu}");
            for (p, q) in [
                (a.twist.vx_m_s, b.twist.vx_m_s),
                (a.twist.vy_m_s, b.twist.vy_m_s),
                (a.twist.w_rad_s, b.twist.w_rad_s),
            ] {
                assert!((p - q).abs() < 1e-9, "{v:?} {mu}: {a:?} {b:?}");
            }
        }
    }

    /// A shift moves a turning box's centre sideways toward the turn (as the load-shifted
    /// Coulomb box), and an offset centre of friction turns a centred push.
    #[test]
    fn shift_and_offset_move_the_centre_of_rotation() {
        let ct = contact([0.015, -0.025], [0.0, 1.0], [0.0, 0.02], 0.0);
        let flat = FrictionLaw::ellipsoid(0.03)
            .unwrap()
            .solve_contact(&ct)
            .unwrap();
        let shifted = FrictionLaw::new(0.03, 2.0, 0.0, 0.0, 0.01, [0.0, 0.0])
            .unwrap()
            .solve_contact(&ct)
            .unwrap();
        assert!(flat.twist.vx_m_s.abs() < 1e-12);
        assert!(
            shifted.twist.vx_m_s * shifted.twist.w_rad_s > 0.0,
            "{shifted:?}"
        );
        let centred = contact([0.0, -0.025], [0.0, 1.0], [0.0, 0.02], 0.0);
        let off = FrictionLaw::new(0.03, 2.0, 0.0, 0.0, 0.0, [0.01, 0.0])
            .unwrap()
            .solve_contact(&centred)
            .unwrap();
        // The centre of friction right of the push line: the box turns clockwise.
        assert!(off.twist.w_rad_s < -0.05, "{off:?}");
    }

    /// The twist direction is the limit surface's normal: `(v, w)` parallel to a numerical
    /// gradient of `H(f, m) = (|f|^p + (|m| / c(psi))^p)^(1/p)` with both anisotropies on.
    #[test]
    fn the_response_is_the_gradient_of_the_limit_surface() {
        let law = FrictionLaw::new(0.03, 1.6, 0.3, -0.7, 0.0, [0.0, 0.0]).unwrap();
        let h = |f: [f64; 2], m: f64| {
            let r = f[0].hypot(f[1]);
            let (cos2, _) = ((f[0] * f[0] - f[1] * f[1]) / (r * r), 0.0);
            let c = law.c_m * (law.anisotropy * cos2).exp();
            let p = 1.0 + (law.shape_p - 1.0) * (law.shape_anisotropy * cos2).exp();
            (r.powf(p) + (m.abs() / c).powf(p)).powf(1.0 / p)
        };
        for (q, ang) in [
            ([0.02, -0.03], 0.3),
            ([-0.01, 0.04], 2.0),
            ([0.03, 0.01], -1.1),
        ] {
            let d = [f64::cos(ang), f64::sin(ang)];
            let m = q[0] * d[1] - q[1] * d[0];
            let (v, w, _, _) = law.response(q, d);
            let e = 1e-7;
            let g = [
                (h([d[0] + e, d[1]], m) - h([d[0] - e, d[1]], m)) / (2.0 * e),
                (h([d[0], d[1] + e], m) - h([d[0], d[1] - e], m)) / (2.0 * e),
                (h(d, m + e) - h(d, m - e)) / (2.0 * e),
            ];
            let k = v[0] / g[0];
            assert!(k > 0.0);
            assert!((v[1] - k * g[1]).abs() < 1e-6 * k, "{v:?} {w} {g:?}");
            assert!(
                (w - k * g[2]).abs() < 1e-5 * k * g[2].abs().max(1.0),
                "{v:?} {w} {g:?}"
            );
        }
    }

    /// Warm starts (the last centre of friction and force direction, the secant search) change
    /// no rollout: the same end pose as cold solves along an oblique, sliding-then-sticking
    /// push.
    #[test]
    fn warm_started_rollouts_are_the_cold_ones() {
        let law = FrictionLaw::new(0.028, 1.7, 0.2, -0.4, 0.009, [0.002, -0.003]).unwrap();
        let warm = WarmLaw {
            law,
            last: std::cell::Cell::new(None),
        };
        let size = BoxSize::new(0.09, 0.07);
        let start = PlanarPose::new(0.4, 0.0, 0.3);
        let path: Vec<[f64; 2]> = (0..=120)
            .map(|k| {
                let s = 0.0005 * f64::from(k);
                start.transform_point([0.012 + 0.35 * s, -0.035 - 0.013 + s])
            })
            .collect();
        for mu_p in [0.0, 0.15, 0.5] {
            let cold =
                simulate_pusher_path(&law, start, size, Edge::NegY, &path, 0.02, 0.012, mu_p)
                    .unwrap()
                    .pose;
            let hot =
                simulate_pusher_path(&warm, start, size, Edge::NegY, &path, 0.02, 0.012, mu_p)
                    .unwrap()
                    .pose;
            assert!(
                (cold.x_m - hot.x_m).abs() < 1e-8,
                "{mu_p}: {cold:?} {hot:?}"
            );
            assert!(
                (cold.y_m - hot.y_m).abs() < 1e-8,
                "{mu_p}: {cold:?} {hot:?}"
            );
            assert!((cold.theta_rad - hot.theta_rad).abs() < 1e-7, "{mu_p}");
            assert!((cold.y_m - start.y_m).abs() > 0.01);
        }
    }

    #[test]
    fn bad_laws_and_tracks_are_errors() {
        assert!(FrictionLaw::new(0.0, 2.0, 0.0, 0.0, 0.0, [0.0, 0.0]).is_err());
        assert!(FrictionLaw::new(0.03, 2.0, 1.5, 0.0, 0.0, [0.0, 0.0]).is_err());
        assert!(FrictionLaw::new(0.03, 0.5, 0.0, 0.0, 0.0, [0.0, 0.0]).is_err());
        assert!(FrictionLaw::new(0.03, 2.0, 0.0, 0.0, f64::NAN, [0.0, 0.0]).is_err());
        assert!(FrictionLaw::new(0.03, 2.0, 0.0, 0.0, 0.0, [f64::INFINITY, 0.0]).is_err());
        let ok = PusherTrack {
            points_m: vec![[0.0, 0.0], [0.0, 0.01]],
            dt_s: 0.1,
            mu_pusher: 0.2,
            radius_m: 0.01,
        };
        assert!(check_track(&ok).is_ok());
        for bad in [
            PusherTrack {
                points_m: vec![],
                ..ok.clone()
            },
            PusherTrack {
                points_m: vec![[0.0, f64::NAN], [0.0, 0.01]],
                ..ok.clone()
            },
            PusherTrack {
                dt_s: 0.0,
                ..ok.clone()
            },
            PusherTrack {
                radius_m: -1.0,
                ..ok.clone()
            },
        ] {
            assert!(check_track(&bad).is_err(), "{bad:?}");
        }
    }
}
