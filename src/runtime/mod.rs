//! The runtime layer of the application: the stack itself. The rig builder ([`rig`]) turns a
//! scenario, a backend spec and the faults into the robot and its arm; [`pushes`] compiles
//! planned pushes into trajectories. The command-line layer (`crate::cli`) depends on this
//! layer, never the reverse.

pub mod pushes;
pub mod rig;
