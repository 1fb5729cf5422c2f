//! The simulator backend of slp: a rapier3d world holding the Schunk LWA3 as a multibody built
//! from the same URDF model the controller uses ([`slp_control::RobotModel`]), the table, the
//! scenario's boxes with Coulomb friction and the hinges between them ([`Sim`]); the arm behind
//! the hal [`slp_hal::Arm`] trait ([`SimArm`], stepped in lockstep: one `write` is one physics
//! step); the simulated lab ([`LabPlant`]: the world as the joints of the emulated LWA3 chain,
//! behind the M5 protocol); and scenario files ([`scenario`]).
//!
//! It is not a controller, a planner or a perception stack: nothing here decides motion. The
//! truth accessors ([`Sim::box_pose`], [`Sim::pusher_position_world`], ...) exist for tests,
//! reports and the camera renderer; the robot's side of the stack must not read them. This is the
//! only crate of slp that touches rapier; its public API speaks nalgebra and hal types.

//!
//! Everything but [`scenario`] needs the default feature `physics`; without it the crate is the
//! scenario format alone.

#[cfg(feature = "physics")]
mod arm;
#[cfg(feature = "physics")]
pub mod camera;
#[cfg(feature = "physics")]
mod error;
#[cfg(feature = "physics")]
mod friction;
#[cfg(feature = "physics")]
pub mod lab;
pub mod scenario;
pub mod support;
#[cfg(feature = "physics")]
pub mod tap;
#[cfg(feature = "physics")]
mod world;

#[cfg(feature = "physics")]
pub use arm::SimArm;
#[cfg(feature = "physics")]
pub use camera::{Scene, SimCamera};
#[cfg(feature = "physics")]
pub use error::SimError;
#[cfg(feature = "physics")]
pub use lab::LabPlant;
#[cfg(feature = "physics")]
pub use tap::{SceneReader, SceneTap, TapScene, scene_tap};
#[cfg(feature = "physics")]
pub use world::{
    Knock, SIDE_LIFT_M, SUPPORT_SPHERE_RADIUS_M, Sim, SimConfig, TABLE_FRICTION, TableFriction,
};
