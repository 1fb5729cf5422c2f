//! Control for slp: the robot model loaded from URDF ([`model`]), forward and inverse kinematics,
//! the Cartesian interpolator, the PD joint loop as a pure allocation-free `step`, and the
//! fixed-rate runner that owns the control thread.
//!
//! This crate knows nothing of rapier or iceoryx2: it drives any [`slp_hal::Arm`] through the hal
//! traits, with time from an injected [`slp_hal::Clock`].

pub mod controller;
pub mod dynamics;
pub mod ik;
pub mod interpolator;
pub mod kinematics;
pub mod model;
pub mod pd;
pub mod rt;
pub mod runner;

pub use controller::{CheckedTrajectory, Controller, ControllerConfig, check_trajectory};
pub use dynamics::{
    Dynamics, ForceEstimate, ForceEstimator, ForceEstimatorConfig, GRAVITY_M_S2, PushForceAverager,
};
pub use ik::{IkConfig, IkError, IkSolution, IkSolver, IkTarget};
pub use interpolator::{
    CartesianReference, Interpolator, MAX_WAYPOINTS, Trajectory, TrajectoryError,
};
pub use kinematics::{ChainFrames, Kinematics};
pub use model::{ModelError, RobotModel};
pub use pd::{PdGains, PdLoop};
