//! The arm trait and its vocabulary.

use serde::{Deserialize, Serialize};

use crate::{Error, JointVec, N_JOINTS, TimestampNs};

/// Joint limits, one entry per joint, from the robot description.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct JointLimits {
    /// Lower position limit, radians.
    pub pos_min_rad: JointVec,
    /// Upper position limit, radians.
    pub pos_max_rad: JointVec,
    /// Symmetric velocity limit, rad/s.
    pub vel_max_rad_s: JointVec,
    /// Symmetric effort (torque) limit, N m.
    pub effort_max_nm: JointVec,
}

impl JointLimits {
    /// True when `q_rad` lies within the position limits (inclusive).
    #[must_use]
    pub fn contains(&self, q_rad: &JointVec) -> bool {
        (0..N_JOINTS).all(|i| q_rad[i] >= self.pos_min_rad[i] && q_rad[i] <= self.pos_max_rad[i])
    }
}

/// A way an arm can be commanded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum CommandMode {
    /// Joint velocities (`qd_rad_s`); the LWA3 modules are velocity-servoed, and so is the
    /// simulated arm.
    Velocity,
    /// Joint positions (`q_rad`), with `qd_rad_s` as the velocity feed-forward.
    Position,
}

/// The set of command modes an arm accepts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct CommandModes {
    /// Accepts [`CommandMode::Velocity`].
    pub velocity: bool,
    /// Accepts [`CommandMode::Position`].
    pub position: bool,
}

impl CommandModes {
    /// True when `mode` is in the set.
    #[must_use]
    pub const fn supports(&self, mode: CommandMode) -> bool {
        match mode {
            CommandMode::Velocity => self.velocity,
            CommandMode::Position => self.position,
        }
    }
}

/// What an arm is: static facts read once, outside the real-time loop.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmInfo {
    /// Joint names, base to tip, as in the robot description.
    pub joint_names: [String; N_JOINTS],
    /// Joint limits.
    pub limits: JointLimits,
    /// The command modes `write` accepts.
    pub command_modes: CommandModes,
    /// The rate the arm expects `read`/`write` cycles at, Hz (1000 for the simulator, the bus rate
    /// for the LWA3).
    pub control_rate_hz: f64,
    /// Each joint's acceleration limit, rad/s^2, where the arm has one (the LWA3's modules ramp
    /// every velocity change at their ACT_FMAXACC, known once configured); `None`: a joint
    /// follows its commands without one (the simulator's servos). A trajectory that needs more
    /// is slowed down by the check ([`crate`]'s users: `slp_control::check_trajectory`).
    pub acceleration_max_rad_s2: Option<JointVec>,
}

impl ArmInfo {
    /// The control period in nanoseconds.
    #[must_use]
    pub fn period_ns(&self) -> TimestampNs {
        (1e9 / self.control_rate_hz).round() as TimestampNs
    }
}

/// Where an arm is in its lifecycle. `configure` → `Inactive`, `activate` → `Active`,
/// `deactivate` → `Inactive`, `halt` → `Halted` (from anywhere; `configure` again to leave it).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Lifecycle {
    /// Not yet configured.
    Unconfigured,
    /// Configured, motors not enabled: `read` works, `write` does not.
    Inactive,
    /// Motors enabled: `write` is accepted.
    Active,
    /// Stopped after a fault or a `halt`; brakes on.
    Halted,
}

/// One measurement of the arm.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ArmState {
    /// When the joints were sampled, on the backend's clock.
    pub stamp_ns: TimestampNs,
    /// Joint positions, radians.
    pub q_rad: JointVec,
    /// Joint velocities, rad/s.
    pub qd_rad_s: JointVec,
    /// Joint efforts (motor torques), N m; estimated from motor currents on hardware. NaN for a
    /// joint whose effort is not measured (e.g. an LWA3 module whose current is stale or not
    /// read): consumers skip such samples.
    pub effort_nm: JointVec,
}

impl Default for ArmState {
    fn default() -> Self {
        Self {
            stamp_ns: 0,
            q_rad: JointVec::zeros(),
            qd_rad_s: JointVec::zeros(),
            effort_nm: JointVec::zeros(),
        }
    }
}

/// One command to the arm.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ArmCommand {
    /// Which fields the arm acts on.
    pub mode: CommandMode,
    /// Position targets, radians (position mode).
    pub q_rad: JointVec,
    /// Velocity command (velocity mode) or feed-forward (position mode), rad/s.
    pub qd_rad_s: JointVec,
}

impl ArmCommand {
    /// A velocity command.
    #[must_use]
    pub fn velocity(qd_rad_s: JointVec) -> Self {
        Self {
            mode: CommandMode::Velocity,
            q_rad: JointVec::zeros(),
            qd_rad_s,
        }
    }

    /// A velocity command of zero: stop every joint.
    #[must_use]
    pub fn stop() -> Self {
        Self::velocity(JointVec::zeros())
    }

    /// The first joint whose active fields are not finite, if any.
    #[must_use]
    pub fn first_non_finite_joint(&self) -> Option<usize> {
        (0..N_JOINTS).find(|&i| {
            !self.qd_rad_s[i].is_finite()
                || (self.mode == CommandMode::Position && !self.q_rad[i].is_finite())
        })
    }
}

/// A robot arm: the simulator's multibody or the Schunk LWA3 over CAN.
///
/// # Real-time
/// `read` and `write` are called from the control thread once per cycle: implementations must
/// not allocate and must bound their blocking to the cycle's bus or physics work. The lifecycle
/// calls are made outside the loop and may block.
pub trait Arm: Send {
    /// The backend's error type.
    type Error: Error;

    /// Static facts: joint names, limits, command modes, control rate.
    fn info(&self) -> &ArmInfo;

    /// Where the arm is in its lifecycle.
    fn lifecycle(&self) -> Lifecycle;

    /// Probes the hardware and checks it against the description.
    ///
    /// # Errors
    /// When the device does not answer, reports a fault or disagrees with the description.
    fn configure(&mut self) -> Result<(), Self::Error>;

    /// Enables the motors; afterwards `write` is accepted.
    ///
    /// # Errors
    /// When not configured, or the device refuses.
    fn activate(&mut self) -> Result<(), Self::Error>;

    /// Stops motion and disables the motors in an orderly way.
    ///
    /// # Errors
    /// When the device cannot be reached.
    fn deactivate(&mut self) -> Result<(), Self::Error>;

    /// Stops every joint now (brakes on). Must succeed as far as the hardware allows; it is what
    /// the control loop calls on any fault.
    ///
    /// # Errors
    /// When the stop could not be confirmed.
    fn halt(&mut self) -> Result<(), Self::Error>;

    /// Samples the joints into `state`.
    ///
    /// # Errors
    /// When the device does not answer or reports a fault.
    fn read(&mut self, state: &mut ArmState) -> Result<(), Self::Error>;

    /// Sends one command. For the simulator this also advances physics by one control period.
    ///
    /// # Errors
    /// When not active, the mode is unsupported, or the device fails.
    fn write(&mut self, command: &ArmCommand) -> Result<(), Self::Error>;
}
