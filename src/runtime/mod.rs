//! The runtime layer of the application: the stack itself.
//!
//! - [`rig`] turns a scenario, a backend spec and the faults into the robot (model, IK, home
//!   pose) and its arm with its clock; [`pushes`] compiles planned pushes into trajectories;
//!   [`calibration`] is where the marker is held; [`reach`] is the arm's reach for the planner.
//! - [`ipc`] holds the iceoryx2 payloads, the typed topics and the control thread's ports;
//!   [`nodes`] the control, perception, mission and scripted-planner nodes over them; [`run`]
//!   runs the mission's nodes as threads and builds the report; [`track`] runs one scripted
//!   push without them.
//! - [`faults`] injects faults; [`record`] and [`replay`] record every service to MCAP and
//!   replay the planner and perception against a recording.
//!
//! The command-line layer (`crate::cli`) depends on this layer, never the reverse.

pub mod calibration;
pub mod config;
pub mod faults;
pub mod ipc;
pub mod lab_camera;
pub mod logs;
pub mod nodes;
pub mod pushes;
pub mod reach;
pub mod record;
pub mod replay;
pub mod rig;
pub mod run;
pub mod sim_lab;
pub mod track;
