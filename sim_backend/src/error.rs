//! The simulator's error type.

use slp_hal::{CommandMode, ErrorKind, Lifecycle};

/// Everything that can go wrong building or driving the simulator.
///
/// Every variant is `Copy` and carries no `String`, so the same type serves the real-time
/// `read`/`write` path and the set-up path.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SimError {
    /// The call is not allowed in the arm's current lifecycle state (e.g. `write` before
    /// `activate`).
    #[error("{operation} is not allowed while the simulated arm is {state:?}")]
    InvalidState {
        /// The refused call (`"write"`, `"activate"`, ...).
        operation: &'static str,
        /// The state the arm was in.
        state: Lifecycle,
    },
    /// The arm was halted; like the LWA3 modules after HALT it refuses motion until it is
    /// configured again.
    #[error(
        "{operation} refused: the simulated arm is halted (configure it again to leave Halted)"
    )]
    Halted {
        /// The refused call.
        operation: &'static str,
    },
    /// The command mode is not one the simulated arm accepts (it is velocity-servoed only).
    #[error("command mode {mode:?} is not supported by the simulated arm (velocity only)")]
    UnsupportedMode {
        /// The mode that was sent.
        mode: CommandMode,
    },
    /// A command held NaN or an infinite value.
    #[error("command for joint {joint} (0-based) is not finite")]
    NotANumber {
        /// The first offending joint, 0-based.
        joint: usize,
    },
    /// A [`crate::SimConfig`] field is out of range.
    #[error("SimConfig.{field} = {value} is out of range: {expected}")]
    BadConfig {
        /// The field.
        field: &'static str,
        /// Its value (as f64; counts are converted).
        value: f64,
        /// What it must be.
        expected: &'static str,
    },
    /// The initial joint configuration is unusable.
    #[error("q_initial[{joint}] = {value} rad is not finite or outside the joint limits")]
    BadInitialJoint {
        /// The joint, 0-based.
        joint: usize,
        /// The value given.
        value: f64,
    },
    /// A scenario box cannot be simulated (the scenario module validates files; this guards
    /// hand-built scenarios).
    #[error("box {box_index}: {field} is not usable by the simulator ({expected})")]
    BadBox {
        /// The box, 0-based in file order.
        box_index: usize,
        /// The field (`"size"`, `"mass"`, `"friction"`, `"start"`).
        field: &'static str,
        /// What it must be.
        expected: &'static str,
    },
    /// A hinge names a box that does not exist, or joins a box to itself.
    #[error("hinge {hinge}: box index {box_index} is invalid (there are {num_boxes} boxes)")]
    BadHinge {
        /// The hinge, 0-based.
        hinge: usize,
        /// The offending box index.
        box_index: usize,
        /// How many boxes the scenario has.
        num_boxes: usize,
    },
    /// rapier refused to build the arm's multibody (a joint could not be inserted).
    #[error("rapier refused multibody joint {joint} (0-based) of the arm")]
    Multibody {
        /// The joint, 0-based.
        joint: usize,
    },
}

impl slp_hal::Error for SimError {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::InvalidState { .. } => ErrorKind::InvalidState,
            Self::Halted { .. } => ErrorKind::Halted,
            Self::NotANumber { .. } => ErrorKind::NotANumber,
            Self::UnsupportedMode { .. }
            | Self::BadConfig { .. }
            | Self::BadInitialJoint { .. }
            | Self::BadBox { .. }
            | Self::BadHinge { .. }
            | Self::Multibody { .. } => ErrorKind::Configuration,
        }
    }
}
