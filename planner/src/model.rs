//! The [`MotionModel`] trait the planner plans with, its two implementations (the learned
//! viscous model and the Coulomb reference) and [`learn_step`], the generic
//! predict-observe-update step a CLI or the executor runs once per push.

use serde::{Deserialize, Serialize};

use crate::coulomb::{CoulombPatch, Layout};
use crate::error::{PlannerError, finite};
use crate::learner::{
    CProfile, Estimate, LogEkf, Noise, Observation, PaperLaw, PusherTrack, ShiftEkf,
};
use crate::push::{Push, PushOutcome, simulate};
use crate::viscous::Viscous;

/// A model's prediction of a push.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Prediction {
    /// The predicted outcome (final pose, mean force, contact time).
    pub outcome: PushOutcome,
    /// One standard deviation of the final pose's `(x, y, theta)` from the model's parameter
    /// uncertainty; `None` when the model keeps none.
    pub pose_std: Option<[f64; 3]>,
}

/// A motion model of a pushed box: predicts a push primitive, learns from observed outcomes.
pub trait MotionModel {
    /// Predicts the outcome of `push`.
    ///
    /// # Errors
    /// Degenerate inputs ([`Push::check`]) and failed solves; never a NaN pose.
    fn predict(&self, push: &Push) -> Result<Prediction, PlannerError>;

    /// Learns from the observed outcome of `push`. On error the model is unchanged.
    ///
    /// # Errors
    /// Degenerate inputs, and observations the estimator cannot use.
    fn update(&mut self, push: &Push, observed: &Observation) -> Result<(), PlannerError>;
}

/// Log standard deviation of the prior on `c` of [`LearnedViscous::for_box`] (a factor of
/// 1.65): the footprint fixes `c` far better than anything fixes `alpha1` (log std 1.5).
pub const C_PRIOR_LOG_STD: f64 = 0.5;

/// The estimators of the box's motion a learner can run: the viscous family (a
/// [`LearnedViscous`]) and the load-shifted Coulomb model ([`crate::LearnedLoadShift`], which
/// [`LearnedViscous::new`] refuses). The CLI's `--estimator`, the executor
/// ([`crate::ExecConfig::estimator`]) and the tests name them with it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum EstimatorKind {
    /// The paper's law, eqs. (9)-(11).
    Paper,
    /// The iterated EKF on log-parameters over all pushes.
    Rls,
    /// The iterated EKF with the centre of friction's forward shift as a third parameter
    /// ([`crate::ShiftedViscous`], [`ShiftEkf`]); learns from the pusher's executed track when
    /// given one ([`LearnedViscous::update_along`]).
    RlsShift,
    /// The iterated EKF with the effective pusher-box friction as a third parameter, learning
    /// along the pusher's executed track ([`LearnedViscous::update_along`]; prior 0.2).
    RlsPusherFriction,
    /// A convex limit surface, the pusher-box friction and the centre of friction learned
    /// together by a batch fit ([`crate::LearnedFriction`]); not a viscous model.
    Friction,
}

impl EstimatorKind {
    /// Every estimator, in the order the command line lists them.
    pub const ALL: [Self; 5] = [
        Self::Paper,
        Self::Rls,
        Self::RlsShift,
        Self::RlsPusherFriction,
        Self::Friction,
    ];

    /// The name on the command line and in reports (`--estimator NAME`).
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            Self::Paper => "paper",
            Self::Rls => "rls",
            Self::RlsShift => "rls-shift",
            Self::RlsPusherFriction => "rls-friction",
            Self::Friction => "friction",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
enum State {
    Paper(PaperLaw),
    Rls(LogEkf),
    Shift(ShiftEkf),
}

/// The viscous quasi-static model with its online learner.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LearnedViscous {
    state: State,
}

impl LearnedViscous {
    /// A learner from a guess. `prior_log_std`, `noise` and `profile` are used by
    /// [`EstimatorKind::Rls`]; the paper's law is always [`CProfile::Constant`].
    ///
    /// # Errors
    /// As [`LogEkf::new`].
    pub fn new(
        kind: EstimatorKind,
        guess: Viscous,
        prior_log_std: f64,
        noise: Noise,
        profile: CProfile,
    ) -> Result<Self, PlannerError> {
        let state = match kind {
            EstimatorKind::Paper => State::Paper(PaperLaw::new(guess)),
            EstimatorKind::Rls => {
                State::Rls(LogEkf::new(guess, prior_log_std, noise)?.with_profile(profile))
            }
            EstimatorKind::RlsShift => {
                State::Shift(ShiftEkf::new(guess, prior_log_std, noise)?.with_profile(profile))
            }
            EstimatorKind::RlsPusherFriction => State::Shift(
                ShiftEkf::with_pusher_friction(guess, prior_log_std, noise, 0.2)?
                    .with_profile(profile),
            ),
            EstimatorKind::Friction => {
                return Err(PlannerError::Unsupported {
                    what: "the friction estimator is not a viscous model",
                });
            }
        };
        Ok(Self { state })
    }

    /// A learner for a box whose friction is unknown: `c` guessed from the footprint (the mean
    /// distance from the centre of a uniform rectangle, the Coulomb-equivalent `c`), `alpha1`
    /// from a guessed `mu m g / v` with `mu = 0.5` at 1 cm/s; a wide prior on `ln alpha1` (log
    /// std 1.5) and an independent one on `ln c` ([`C_PRIOR_LOG_STD`]), the default camera noise,
    /// and for the RLS estimators the uniform [`CProfile::CoulombShape`] profile (see
    /// [`LearnedViscous::with_profile`] for another layout).
    ///
    /// # Errors
    /// A degenerate size or a non-positive mass.
    pub fn for_box(
        kind: EstimatorKind,
        length_m: f64,
        width_m: f64,
        mass_kg: f64,
    ) -> Result<Self, PlannerError> {
        let c = CoulombPatch::uniform(length_m, width_m, 0.5, 1.0)?.equivalent_c_m();
        finite(mass_kg, "mass")?;
        if mass_kg <= 0.0 {
            return Err(PlannerError::BadParameter {
                name: "mass_kg",
                value: mass_kg,
                expected: "> 0",
            });
        }
        let alpha1 = 0.5 * mass_kg * 9.81 / 0.01;
        Ok(Self::new(
            kind,
            Viscous::new(alpha1, alpha1 * c * c)?,
            1.5,
            Noise::default(),
            CProfile::CoulombShape(Layout::Uniform),
        )?
        .with_c_prior(C_PRIOR_LOG_STD))
    }

    /// The same learner with its prior on `ln c` independent of `ln alpha1`'s, with standard
    /// deviation `c_log_std` (RLS estimators only; see [`crate::LogEkf::with_c_prior`]).
    #[must_use]
    pub fn with_c_prior(mut self, c_log_std: f64) -> Self {
        match &mut self.state {
            State::Paper(_) => {}
            State::Rls(e) => *e = e.with_c_prior(c_log_std),
            State::Shift(e) => *e = e.with_c_prior(c_log_std),
        }
        self
    }

    /// The same learner with another profile (RLS only; the paper's law ignores it).
    #[must_use]
    pub fn with_profile(mut self, profile: CProfile) -> Self {
        match &mut self.state {
            State::Rls(e) => *e = e.with_profile(profile),
            State::Shift(e) => *e = e.with_profile(profile),
            State::Paper(_) => {}
        }
        self
    }

    /// The current viscous model (for [`CProfile::CoulombShape`], at its reference).
    #[must_use]
    pub fn model(&self) -> Viscous {
        match &self.state {
            State::Paper(p) => p.model,
            State::Rls(e) => e.model(),
            State::Shift(e) => e.model(),
        }
    }

    /// The viscous model the learner predicts `push` with (its profile applied).
    ///
    /// # Errors
    /// As [`CProfile::gain`].
    pub fn model_for(&self, push: &Push) -> Result<Viscous, PlannerError> {
        match &self.state {
            State::Paper(p) => Ok(p.model),
            State::Rls(e) => e.model_for(push),
            State::Shift(e) => Ok(e.law_for(push)?.viscous),
        }
    }

    /// The centre-of-friction shift and its standard deviation, m ([`EstimatorKind::RlsShift`]
    /// only).
    #[must_use]
    pub fn shift_m(&self) -> Option<(f64, f64)> {
        match &self.state {
            State::Shift(e) if e.third == crate::learner::ThirdState::Shift => Some(e.shift_m()),
            _ => None,
        }
    }

    /// The learned effective pusher-box friction ([`EstimatorKind::RlsPusherFriction`] only).
    #[must_use]
    pub fn pusher_friction(&self) -> Option<f64> {
        match &self.state {
            State::Shift(e) => e.pusher_friction(),
            _ => None,
        }
    }

    /// Learns from the outcome of `push` executed by a pusher along `track` (for
    /// [`EstimatorKind::RlsShift`]; the other estimators learn from the primitive, as
    /// [`MotionModel::update`]). On error the model is unchanged.
    ///
    /// # Errors
    /// As [`MotionModel::update`], and a degenerate track.
    pub fn update_along(
        &mut self,
        push: &Push,
        track: &PusherTrack,
        observed: &Observation,
    ) -> Result<(), PlannerError> {
        match &mut self.state {
            State::Shift(e) => e.update_along(push, track, observed),
            _ => self.update(push, observed),
        }
    }

    /// The outcome of `push` executed by a pusher along `track` (its friction included: the
    /// learned one for [`EstimatorKind::RlsPusherFriction`], the track's otherwise), at the
    /// estimate. The pusher of [`crate::pusher_path`] slips on the face at `omega * radius`, so
    /// with pusher friction this is what the arm's path does, not the frictionless primitive of
    /// [`MotionModel::predict`]. No uncertainty is propagated (`pose_std` is `None`).
    ///
    /// # Errors
    /// As [`PusherTrack::simulate`].
    pub fn predict_along(
        &self,
        push: &Push,
        track: &PusherTrack,
    ) -> Result<Prediction, PlannerError> {
        push.check()?;
        let mu_p = self.pusher_friction().unwrap_or(track.mu_pusher);
        let law = match &self.state {
            State::Shift(e) => e.law_for(push)?,
            _ => crate::ShiftedViscous::new(self.model_for(push)?, 0.0)?,
        };
        Ok(Prediction {
            outcome: track.simulate(&law, push, mu_p)?,
            pose_std: None,
        })
    }

    /// The current estimate and its uncertainty.
    #[must_use]
    pub fn estimate(&self) -> Estimate {
        match &self.state {
            State::Paper(p) => p.estimate(),
            State::Rls(e) => e.estimate(),
            State::Shift(e) => e.estimate(),
        }
    }
}

impl MotionModel for LearnedViscous {
    fn predict(&self, push: &Push) -> Result<Prediction, PlannerError> {
        let outcome = match &self.state {
            State::Shift(e) => simulate(&e.law_for(push)?, push)?,
            _ => simulate(&self.model_for(push)?, push)?,
        };
        let pose_std = match &self.state {
            State::Paper(_) => None,
            State::Rls(e) => Some(e.prediction_std(push)?),
            State::Shift(e) => Some(e.prediction_std(push)?),
        };
        Ok(Prediction { outcome, pose_std })
    }

    fn update(&mut self, push: &Push, observed: &Observation) -> Result<(), PlannerError> {
        match &mut self.state {
            State::Paper(p) => p.update(push, observed),
            State::Rls(e) => e.update(push, observed),
            State::Shift(e) => e.update(push, observed),
        }
    }
}

/// The Coulomb reference model: box-table friction `mu`, weight `mass_kg * g`, a pressure
/// layout. Its kinematics do not depend on `mu` or the mass (quasi-static Coulomb friction is
/// homogeneous), only its forces; it does not learn.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CoulombModel {
    /// Box-table friction coefficient.
    pub mu: f64,
    /// Box mass, kg.
    pub mass_kg: f64,
    /// Pressure layout.
    pub layout: Layout,
}

/// Standard gravity, m/s^2.
pub const G_M_S2: f64 = 9.81;

impl CoulombModel {
    /// The friction patch of a box of this model.
    ///
    /// # Errors
    /// As [`CoulombPatch::uniform`] and [`CoulombPatch::grid`].
    pub fn patch(&self, length_m: f64, width_m: f64) -> Result<CoulombPatch, PlannerError> {
        CoulombPatch::with_layout(
            length_m,
            width_m,
            self.layout,
            self.mu,
            self.mass_kg * G_M_S2,
        )
    }
}

impl MotionModel for CoulombModel {
    fn predict(&self, push: &Push) -> Result<Prediction, PlannerError> {
        push.check()?;
        let patch = self.patch(push.size.length_m, push.size.width_m)?;
        Ok(Prediction {
            outcome: simulate(&patch, push)?,
            pose_std: Some([0.0; 3]),
        })
    }

    /// The reference does not learn: checks the inputs and returns.
    fn update(&mut self, push: &Push, observed: &Observation) -> Result<(), PlannerError> {
        push.check()?;
        if observed.pose.is_finite() {
            Ok(())
        } else {
            Err(PlannerError::NotFinite {
                what: "observed pose",
            })
        }
    }
}

/// The record of one predict-observe-update step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StepReport {
    /// What the model predicted before it saw the outcome.
    pub prediction: Prediction,
    /// Distance between the predicted and the observed final position, metres.
    pub prediction_error_m: f64,
    /// Absolute difference of predicted and observed final heading, radians (wrapped).
    pub prediction_error_rad: f64,
}

/// One push of the learning loop, generic over the model: predict (with what was learned from
/// the earlier pushes only), compare with the observation, then update.
///
/// # Errors
/// The model's prediction or update errors. When the update fails, the report is lost but the
/// model is unchanged; call [`MotionModel::predict`] first yourself to keep it.
pub fn learn_step<M: MotionModel + ?Sized>(
    model: &mut M,
    push: &Push,
    observed: &Observation,
) -> Result<StepReport, PlannerError> {
    let prediction = model.predict(push)?;
    let p = prediction.outcome.pose;
    let report = StepReport {
        prediction,
        prediction_error_m: (p.x_m - observed.pose.x_m).hypot(p.y_m - observed.pose.y_m),
        prediction_error_rad: slp_hal::math::wrap_angle(p.theta_rad - observed.pose.theta_rad)
            .abs(),
    };
    model.update(push, observed)?;
    Ok(report)
}

/// One line of the `slp learn` report, with the JSON field names: `push` (from 1),
/// `alpha1`, `alpha2` (null without a force estimate), `c`, `c_std` (null for the paper's law),
/// `prediction_error_m`, `prediction_error_rad`; and for the load-shifted Coulomb estimator
/// ([`crate::LearnedLoadShift`]) `mu` and `mu_log_std` (absent for the others). Push k's
/// prediction used pushes 1..k-1 only (it comes from [`learn_step`]); the estimate is the one
/// after push k.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PushRecord {
    /// Push number, from 1.
    pub push: usize,
    /// `alpha1` after this push, N s/m.
    pub alpha1: Option<f64>,
    /// `alpha2` after this push, N m s/rad.
    pub alpha2: Option<f64>,
    /// `c` after this push, metres.
    #[serde(rename = "c")]
    pub c_m: f64,
    /// One standard deviation of `c`, metres.
    #[serde(rename = "c_std")]
    pub c_std_m: Option<f64>,
    /// Position error of the prediction made before this push, metres.
    pub prediction_error_m: f64,
    /// Heading error of the prediction made before this push, radians.
    pub prediction_error_rad: f64,
    /// The box-table friction learned after this push ([`crate::LearnedLoadShift`] only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mu: Option<f64>,
    /// Its log standard deviation.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mu_log_std: Option<f64>,
}

impl PushRecord {
    /// The record of push number `push` (from 1) from its step report and the estimate after it.
    #[must_use]
    pub fn new(push: usize, report: &StepReport, estimate: &Estimate) -> Self {
        Self {
            push,
            alpha1: estimate.alpha1,
            alpha2: estimate.alpha2,
            c_m: estimate.c_m,
            c_std_m: estimate.c_std_m,
            prediction_error_m: report.prediction_error_m,
            prediction_error_rad: report.prediction_error_rad,
            mu: None,
            mu_log_std: None,
        }
    }
}
