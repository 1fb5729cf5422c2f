//! The hardware abstraction layer of slp: the vocabulary every other crate speaks (fixed-size joint
//! vectors, planar and spatial poses, nanosecond timestamps, units in names), the hardware traits
//! ([`Arm`], [`Camera`], [`Clock`]), their shared error vocabulary ([`ErrorKind`]), wrappers that
//! implement the same traits (the [`Limited`] safety layer, the [`Faulty`] fault injector) and
//! the Schunk LWA3 CAN driver ([`lwa3`]).
//!
//! This crate depends on no other crate of slp. It holds no algorithm and no simulator: the
//! rapier simulator lives in `slp-sim`, the kinematics in `slp-control`, the cameras other than
//! [`NoCamera`] in `slp-sim` and `slp-perception`. [`math`] holds the seeded generator every
//! crate draws from and the planner's angle wrap.
//!
//! # Frames
//! The world frame is the robot base frame: z up, the table top is the plane z = 0 (REP 103).
//! Transforms read right to left: `t_world_tool * p_tool` is a world point.

pub mod alloc_count;
mod arm;
mod camera;
mod clock;
mod error;
mod faulty;
mod footprint;
mod limited;
pub mod lwa3;
pub mod math;
pub mod text;
mod types;

pub use arm::{
    Arm, ArmCommand, ArmInfo, ArmState, CommandMode, CommandModes, JointLimits, Lifecycle,
};
pub use camera::{Camera, CameraInfo, GrayFrame, NoCamera, NoCameraError};
pub use clock::{Clock, MonotonicClock, ScaledClock, SimClock};
pub use error::{Error, ErrorKind};
pub use faulty::{ArmFault, Faulty, FaultyError, ScheduledFault};
pub use footprint::BoxFootprint;
pub use limited::{Limited, LimitedError};
pub use types::{
    Backend, CartesianWaypoint, JointVec, N_JOINTS, PlanarPose, SpatialPose, TimestampNs, Vec3,
};
