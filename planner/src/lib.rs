//! Planning for slp: motion models of pushed boxes (the Coulomb reference and the viscous
//! quasi-static model of paper section III), the online learner of their parameters, and the
//! push primitives they predict. The RRT over the 3N configuration space and the executor state
//! machine (section IV) come with the planning issue.
//!
//! It is a pure library: no threads, no IPC, no simulator, no camera.

pub mod coulomb;
pub mod error;
pub mod learner;
pub mod model;
pub mod push;
pub mod viscous;

pub use coulomb::{CoulombPatch, Layout, SupportPoint};
pub use error::PlannerError;
pub use learner::{CProfile, Estimate, LogEkf, Noise, Observation, PaperLaw};
pub use model::{
    CoulombModel, EstimatorKind, LearnedViscous, MotionModel, Prediction, StepReport, learn_step,
};
pub use push::{
    BoxSize, Contact, ContactMode, ContactSolution, Edge, Push, PushOutcome, PusherMotion,
    QuasiStatic, Twist, Wrench, advance, simulate,
};
pub use viscous::{NormalPush, Viscous};
