//! The runtime layer of the application: the stack itself. The rig builder ([`rig`]) turns a
//! scenario, a backend spec and the faults into the robot and its arm; [`pushes`] compiles
//! planned pushes into trajectories. The command-line layer (`crate::cli`) depends on this
//! layer, never the reverse.

pub mod calibration;
pub mod pushes;
pub mod reach;
pub mod rig;
pub mod run;
pub mod track;
