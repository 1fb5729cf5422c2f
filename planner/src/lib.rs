//! Planning for slp: motion models of pushed boxes (the Coulomb reference and the viscous
//! quasi-static model of paper section III), the online learner of their parameters, and the
//! push primitives they predict; the RRT push planner over the 3N configuration space and the
//! executor state machine that runs plans against a world and replans (section IV).
//!
//! It is a pure library: no threads, no IPC, no simulator, no camera. Inputs are checked:
//! degenerate pushes (zero length, offset beyond the edge, NaN, zero-area box) are
//! [`PlannerError`]s, never NaN results.
//!
//! # Map
//! - [`push`]: the vocabulary ([`Push`], [`Edge`], [`Twist`], [`Contact`]) and [`simulate`], which
//!   integrates any [`QuasiStatic`] contact law over a push.
//! - [`coulomb`]: [`CoulombPatch`], the friction load of a box for a twist (closed form) and its
//!   quasi-static push solve.
//! - [`load_shift`]: [`LoadShifted`], the Coulomb push of a box whose support loads follow the
//!   push's tipping moment.
//! - [`viscous`]: [`Viscous`], eqs. (6)-(8) and the position-controlled form.
//! - [`friction_learner`]: [`LearnedFriction`], a limit surface, pusher friction and centre of
//!   friction learned from a box's pushes ([`FrictionLaw`]).
//! - [`learner`]: the paper's law eqs. (9)-(11) ([`PaperLaw`]) and the log-parameter EKF
//!   ([`LogEkf`]).
//! - [`logged`]: [`logged_push`], a push as a log records it (a timed pusher path) in these
//!   terms.
//! - [`push_log`]: push logs (JSON Lines: a lab's, another simulator's, `slp run`'s), read
//!   strictly with line and field.
//! - [`model`]: the [`MotionModel`] trait, [`LearnedViscous`], [`CoulombModel`] and
//!   [`learn_step`].
//! - [`problem`]: the planning vocabulary ([`Problem`], [`Tolerance`], [`Reach`], [`Plan`]).
//! - [`geometry`]: footprints, the exact rectangle test, table bounds, the pusher as a (swept)
//!   disc.
//! - [`rrt`]: [`plan`], [`steer`], [`pusher_path`], [`check_plan`]; [`PlanningModel`], a learned
//!   model frozen for one planning run.
//! - [`executor`]: the [`Executor`] state machine over a [`World`] (observe, push), paper IV-C.
//!
//! # The learning loop (what `slp learn` runs per push)
//! ```
//! use slp_hal::PlanarPose;
//! use slp_planner::{
//!     BoxSize, CoulombModel, Edge, EstimatorKind, Layout, LearnedViscous, MotionModel,
//!     Observation, Push, PusherMotion, learn_step,
//! };
//!
//! // The box as the camera sees it (size from the identification), mass from the scenario.
//! let mut model = LearnedViscous::for_box(EstimatorKind::Rls, 0.08, 0.06, 0.3)?;
//! // Stand-in for the world: the Coulomb reference.
//! let world = CoulombModel { mu: 0.4, mass_kg: 0.3, layout: Layout::Grid(4) };
//! let mut pose = PlanarPose::new(0.45, 0.05, 0.0);
//! for (k, (edge, offset_m)) in [(Edge::NegY, 0.01), (Edge::PosX, -0.008)].into_iter().enumerate() {
//!     let push = Push {
//!         start: pose,
//!         size: BoxSize::new(0.08, 0.06),
//!         edge,
//!         offset_m,
//!         motion: PusherMotion::BodyNormal { speed_m_s: 0.01 },
//!         duration_s: 5.0,
//!         pusher_radius_m: 0.01,
//!     };
//!     // Execute the push and observe (the camera's pose after it; force from J^T F = tau).
//!     let observed = Observation { pose: world.predict(&push)?.outcome.pose, mean_force_n: None };
//!     // Predict with pushes 1..k only, then learn from this one.
//!     let report = learn_step(&mut model, &push, &observed)?;
//!     let est = model.estimate();
//!     println!(
//!         "push {}: c = {:.4} m +- {:?}, error {:.1} mm {:.2} rad",
//!         k + 1,
//!         est.c_m,
//!         est.c_std_m,
//!         report.prediction_error_m * 1e3,
//!         report.prediction_error_rad
//!     );
//!     pose = observed.pose;
//! }
//! assert!(model.estimate().c_std_m.is_some() && model.estimate().alpha1.is_none());
//! # Ok::<(), slp_planner::PlannerError>(())
//! ```

pub mod coulomb;
pub mod error;
pub mod executor;
pub mod friction_learner;
pub mod geometry;
pub mod hinged;
mod kalman;
pub mod learner;
pub mod load_shift;
pub mod logged;
pub mod model;
pub mod problem;
pub mod push;
pub mod push_log;
pub mod rrt;
pub mod viscous;

pub use coulomb::{CoulombPatch, Layout, SupportPoint};
pub use error::PlannerError;
pub use executor::{
    BoxOutcome, ExecConfig, ExecEvent, ExecModel, ExecReport, ExecTuning, ExecutedPush, Executor,
    ExecutorBuilder, Learning, PairLearned, Phase, PlanTuning, PlanningCase, Progress,
    PushFeedback, Step, StopReason, World, WorldError,
};
pub use friction_learner::{FrictionEstimate, FrictionLaw, LearnedFriction};
pub use geometry::Footprint;
pub use hinged::{
    ArticulatedPose, BendRange, HingedPair, PairEkf, PairEstimate, PairObservation, PairOutcome,
    PairPush, PairSolution,
};
pub use learner::{
    CProfile, Estimate, LogEkf, Noise, Observation, PaperLaw, PusherTrack, SHIFT_PRIOR_STD_M,
    ShiftEkf, ThirdState,
};
pub use load_shift::{LearnedLoadShift, LoadShifted};
pub use logged::{LOGGED_DT_S, LoggedPushPlan, logged_push};
pub use model::{
    C_PRIOR_LOG_STD, CoulombModel, EstimatorKind, LearnedViscous, MotionModel, Prediction,
    PushRecord, StepReport, learn_step,
};
pub use problem::{
    Annulus, Anywhere, Plan, PlanStats, PlanStep, Problem, Reach, Table, Tolerance, angle_error,
    pose_error, symmetry_period,
};
pub use push::{
    BoxSize, Contact, ContactMode, ContactSolution, Edge, OffsetCentre, Push, PushOutcome,
    PusherMotion, QuasiStatic, Twist, Wrench, advance, simulate, simulate_pusher_path,
};
pub use rrt::{
    PlanError, PlanningModel, RrtConfig, STOP_POLL_ITERATIONS, check_plan, plan, plan_hinged_until,
    pusher_path, shallow_face, start_off_table_allowance_m, start_overlap_allowance_m, steer,
};
pub use viscous::{NormalPush, ShiftedViscous, Viscous};
