//! The payloads of the slp services: fixed-size `#[repr(C)]` values that iceoryx2 moves through
//! shared memory without serialising, and their conversions to and from the library types.
//!
//! Every payload has a stable `type_name` so two processes built from the same source agree on
//! it. The layout is plain data (no pointers, no `Option`, no enums with payloads): flags and
//! kinds are integers, optional values are a value plus a flag.

use iceoryx2::prelude::ZeroCopySend;
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use slp_control::Trajectory;
use slp_control::controller::RejectReason;
use slp_control::interpolator::{MAX_WAYPOINTS, TrajectoryError};
use slp_control::runner::{RunnerEvent, RunnerStatus};
use slp_hal::{
    ArmState, CartesianWaypoint, ErrorKind, GrayFrame, JointVec, PlanarPose, TimestampNs,
};

/// Joints of the arm, as carried in the payloads.
pub const N_JOINTS: usize = 7;

/// Most tracked boxes one [`ObjectListMsg`] carries.
pub const MAX_OBJECTS: usize = 16;

fn joints_to_array(v: &JointVec) -> [f64; N_JOINTS] {
    let mut a = [0.0; N_JOINTS];
    a.copy_from_slice(v.as_slice());
    a
}

/// Measured joint state: what the control thread read from the arm this tick.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("slp::JointStateMsg")]
pub struct JointStateMsg {
    /// When the joints were sampled, on the control loop's clock, ns.
    pub stamp_ns: u64,
    /// Control tick the state was read in.
    pub tick: u64,
    /// Joint positions, rad.
    pub q_rad: [f64; N_JOINTS],
    /// Joint velocities, rad/s.
    pub qd_rad_s: [f64; N_JOINTS],
    /// Joint efforts, N m.
    pub effort_nm: [f64; N_JOINTS],
}

impl JointStateMsg {
    /// The message for `state`, read in control tick `tick`.
    #[must_use]
    pub fn from_state(state: &ArmState, tick: u64) -> Self {
        Self {
            stamp_ns: state.stamp_ns,
            tick,
            q_rad: joints_to_array(&state.q_rad),
            qd_rad_s: joints_to_array(&state.qd_rad_s),
            effort_nm: joints_to_array(&state.effort_nm),
        }
    }

    /// Back to the hal type.
    #[must_use]
    pub fn to_state(&self) -> ArmState {
        ArmState {
            stamp_ns: self.stamp_ns,
            q_rad: JointVec::from_column_slice(&self.q_rad),
            qd_rad_s: JointVec::from_column_slice(&self.qd_rad_s),
            effort_nm: JointVec::from_column_slice(&self.effort_nm),
        }
    }
}

/// Pose of the pusher (tool) frame in the world, from the measured joints.
///
/// # Frames
/// `t_world_tool`: translation in metres, rotation as a unit quaternion `[i, j, k, w]`.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("slp::ToolPoseMsg")]
pub struct ToolPoseMsg {
    /// When the joints it was computed from were sampled, ns.
    pub stamp_ns: u64,
    /// Translation of `t_world_tool`, m.
    pub position_m: [f64; 3],
    /// Rotation of `t_world_tool`, quaternion `[i, j, k, w]`.
    pub rotation_ijkw: [f64; 4],
    /// The Cartesian reference the controller tracked this tick, m.
    pub reference_m: [f64; 3],
    /// Distance between reference and measured pusher centre, m.
    pub tracking_error_m: f64,
}

impl Default for ToolPoseMsg {
    fn default() -> Self {
        Self {
            stamp_ns: 0,
            position_m: [0.0; 3],
            rotation_ijkw: [0.0, 0.0, 0.0, 1.0],
            reference_m: [0.0; 3],
            tracking_error_m: 0.0,
        }
    }
}

impl ToolPoseMsg {
    /// The message for `t_world_tool` at `stamp_ns`.
    #[must_use]
    pub fn from_pose(stamp_ns: TimestampNs, t_world_tool: &Isometry3<f64>) -> Self {
        let t = t_world_tool.translation.vector;
        let q = t_world_tool.rotation.quaternion();
        Self {
            stamp_ns,
            position_m: [t.x, t.y, t.z],
            rotation_ijkw: [q.i, q.j, q.k, q.w],
            ..Self::default()
        }
    }

    /// `t_world_tool` (the quaternion is renormalised).
    #[must_use]
    pub fn pose(&self) -> Isometry3<f64> {
        let [i, j, k, w] = self.rotation_ijkw;
        let [x, y, z] = self.position_m;
        Isometry3::from_parts(
            Translation3::new(x, y, z),
            UnitQuaternion::from_quaternion(Quaternion::new(w, i, j, k)),
        )
    }
}

/// One timed Cartesian waypoint of the pusher centre.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("slp::WaypointMsg")]
pub struct WaypointMsg {
    /// x, m.
    pub x_m: f64,
    /// y, m.
    pub y_m: f64,
    /// z above the table top, m.
    pub z_m: f64,
    /// Tool yaw, rad.
    pub yaw_rad: f64,
    /// Time from the trajectory's start, s.
    pub t_s: f64,
}

impl From<CartesianWaypoint> for WaypointMsg {
    fn from(w: CartesianWaypoint) -> Self {
        Self {
            x_m: w.x_m,
            y_m: w.y_m,
            z_m: w.z_m,
            yaw_rad: w.yaw_rad,
            t_s: w.t_s,
        }
    }
}

impl From<WaypointMsg> for CartesianWaypoint {
    fn from(w: WaypointMsg) -> Self {
        Self {
            x_m: w.x_m,
            y_m: w.y_m,
            z_m: w.z_m,
            yaw_rad: w.yaw_rad,
            t_s: w.t_s,
        }
    }
}

/// What the control node does once this trajectory is finished.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum AfterTrajectory {
    /// Hold at the end and wait for the next trajectory.
    Hold = 0,
    /// Hold, let the arm settle, then stop the control loop: the mission is over.
    StopWhenIdle = 1,
}

/// A trajectory for the control node: a bounded list of timed waypoints with a sequence number.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("slp::TrajectoryMsg")]
pub struct TrajectoryMsg {
    /// Sequence number chosen by the planner; echoed in [`ControlStatusMsg`]. 0 is reserved for
    /// "none".
    pub seq: u64,
    /// Waypoints used, at most [`MAX_WAYPOINTS`].
    pub len: u32,
    /// [`AfterTrajectory`] as an integer.
    pub after: u32,
    /// The waypoints; only the first `len` count.
    pub waypoints: [WaypointMsg; MAX_WAYPOINTS],
}

impl Default for TrajectoryMsg {
    fn default() -> Self {
        Self {
            seq: 0,
            len: 0,
            after: AfterTrajectory::Hold as u32,
            waypoints: [WaypointMsg::default(); MAX_WAYPOINTS],
        }
    }
}

/// Why a [`TrajectoryMsg`] is not a trajectory.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum TrajectoryMsgError {
    /// `len` is larger than the array.
    #[error("trajectory {seq} claims {len} waypoints, at most {max} fit")]
    Length {
        /// Its sequence number.
        seq: u64,
        /// The claimed length.
        len: u32,
        /// The capacity.
        max: usize,
    },
    /// `after` is not a known [`AfterTrajectory`].
    #[error("trajectory {seq}: unknown after-trajectory code {code}")]
    After {
        /// Its sequence number.
        seq: u64,
        /// The code.
        code: u32,
    },
    /// The waypoints are not a valid trajectory.
    #[error("trajectory {seq}: {source}")]
    Invalid {
        /// Its sequence number.
        seq: u64,
        /// Why.
        source: TrajectoryError,
    },
}

impl TrajectoryMsg {
    /// The message for `trajectory`.
    #[must_use]
    pub fn from_trajectory(trajectory: &Trajectory, after: AfterTrajectory) -> Self {
        let mut m = Self {
            seq: trajectory.seq,
            after: after as u32,
            ..Self::default()
        };
        let wps = trajectory.waypoints();
        // A Trajectory holds at most MAX_WAYPOINTS, so this always fits.
        for (dst, src) in m.waypoints.iter_mut().zip(wps) {
            *dst = (*src).into();
        }
        m.len = u32::try_from(wps.len().min(MAX_WAYPOINTS)).unwrap_or(0);
        m
    }

    /// What to do after it.
    ///
    /// # Errors
    /// [`TrajectoryMsgError::After`] for an unknown code.
    pub fn after(&self) -> Result<AfterTrajectory, TrajectoryMsgError> {
        match self.after {
            0 => Ok(AfterTrajectory::Hold),
            1 => Ok(AfterTrajectory::StopWhenIdle),
            code => Err(TrajectoryMsgError::After {
                seq: self.seq,
                code,
            }),
        }
    }

    /// The trajectory, validated as [`Trajectory::new`] does.
    ///
    /// # Errors
    /// [`TrajectoryMsgError`] when the length is out of range or the waypoints are invalid.
    pub fn to_trajectory(&self) -> Result<Trajectory, TrajectoryMsgError> {
        let len = usize::try_from(self.len).unwrap_or(usize::MAX);
        let Some(wps) = self.waypoints.get(..len) else {
            return Err(TrajectoryMsgError::Length {
                seq: self.seq,
                len: self.len,
                max: MAX_WAYPOINTS,
            });
        };
        let mut out = [CartesianWaypoint::default(); MAX_WAYPOINTS];
        for (dst, src) in out.iter_mut().zip(wps) {
            *dst = (*src).into();
        }
        Trajectory::new(self.seq, &out[..len]).map_err(|source| TrajectoryMsgError::Invalid {
            seq: self.seq,
            source,
        })
    }
}

/// The control loop's mode, as published.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum ControlMode {
    /// Holding position, no trajectory active.
    Holding = 0,
    /// Tracking a trajectory.
    Tracking = 1,
    /// The loop stopped; the arm is deactivated.
    Stopped = 2,
    /// The arm faulted; it was halted and the loop stopped.
    Faulted = 3,
}

impl ControlMode {
    /// From the wire code; unknown codes read as `Faulted` (the safe reading).
    #[must_use]
    pub fn from_code(code: u32) -> Self {
        match code {
            0 => Self::Holding,
            1 => Self::Tracking,
            2 => Self::Stopped,
            _ => Self::Faulted,
        }
    }
}

/// The event of a status, as published.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum EventCode {
    /// No event.
    None = 0,
    /// A trajectory started (`event_seq`).
    Started = 1,
    /// A trajectory finished (`event_seq`).
    Done = 2,
    /// A trajectory was refused or aborted (`event_seq`, `reject_code`).
    Rejected = 3,
    /// The arm faulted (`fault_kind`).
    Fault = 4,
    /// The arm settled after trajectory `event_seq` (0: before any).
    Settled = 5,
}

/// Code of a [`RejectReason`] on the wire (0 = none).
#[must_use]
pub fn reject_code(reason: &RejectReason) -> u32 {
    match reason {
        RejectReason::StartTooFar { .. } => 1,
        RejectReason::BelowTable { .. } => 2,
        RejectReason::Unreachable { .. } => 3,
        RejectReason::TrackingLost { .. } => 4,
        // RejectReason is non_exhaustive: a reason added later still reads as a refusal.
        _ => 99,
    }
}

/// Code of an [`ErrorKind`] on the wire (0 = none).
#[must_use]
pub fn fault_code(kind: ErrorKind) -> u32 {
    match kind {
        ErrorKind::InvalidState => 1,
        ErrorKind::LimitViolation => 2,
        ErrorKind::NotANumber => 3,
        ErrorKind::Timeout => 4,
        ErrorKind::Communication => 5,
        ErrorKind::DeviceFault => 6,
        ErrorKind::Halted => 7,
        ErrorKind::Configuration => 8,
        _ => 99,
    }
}

/// The [`ErrorKind`] of a wire code, `None` for 0.
#[must_use]
pub fn fault_kind(code: u32) -> Option<ErrorKind> {
    Some(match code {
        0 => return None,
        1 => ErrorKind::InvalidState,
        2 => ErrorKind::LimitViolation,
        3 => ErrorKind::NotANumber,
        4 => ErrorKind::Timeout,
        5 => ErrorKind::Communication,
        6 => ErrorKind::DeviceFault,
        7 => ErrorKind::Halted,
        8 => ErrorKind::Configuration,
        _ => ErrorKind::Other,
    })
}

/// The control thread's status. Besides the event of this tick (which a slow reader may miss)
/// it carries sticky fields (`last_*_seq`, counters) so the newest status alone says where the
/// loop is.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("slp::ControlStatusMsg")]
pub struct ControlStatusMsg {
    /// Control tick.
    pub tick: u64,
    /// Stamp of the joint state of this tick, ns.
    pub stamp_ns: u64,
    /// [`ControlMode`] code.
    pub mode: u32,
    /// [`EventCode`] of this tick.
    pub event: u32,
    /// Sequence number the event is about (0 = none).
    pub event_seq: u64,
    /// Sequence of the trajectory being tracked (0 = none).
    pub active_seq: u64,
    /// Last trajectory started (0 = none yet).
    pub last_started_seq: u64,
    /// Last trajectory finished (0 = none yet): the done flag for `seq` is
    /// `last_done_seq == seq`.
    pub last_done_seq: u64,
    /// Last trajectory refused or aborted (0 = none yet).
    pub last_rejected_seq: u64,
    /// Why it was refused ([`reject_code`]; 0 = none).
    pub reject_code: u32,
    /// [`fault_code`] of the fault that stopped the loop (0 = none).
    pub fault_kind: u32,
    /// Deadline overruns so far.
    pub overruns: u64,
    /// Distance between reference and measured pusher, m.
    pub tracking_error_m: f64,
    /// The trajectory after which the arm last settled ([`RunnerEvent::Settled`]); a new
    /// trajectory's start resets it to 0. In lockstep the loop freezes there: the world holds
    /// still for perception and the planner.
    pub last_settled_seq: u64,
    /// Settle count so far (tells two settles after the same trajectory apart).
    pub settles: u64,
    /// Stamp of the tick that started `last_started_seq`, ns (the trajectory's time zero).
    pub last_started_stamp_ns: u64,
}

impl ControlStatusMsg {
    /// Folds one runner status into `self` (the sticky fields carry over from the previous one).
    pub fn update(&mut self, s: &RunnerStatus) {
        self.tick = s.tick;
        self.stamp_ns = s.state.stamp_ns;
        self.active_seq = s.output.active_seq.unwrap_or(0);
        self.mode = if s.output.active_seq.is_some() {
            ControlMode::Tracking as u32
        } else {
            ControlMode::Holding as u32
        };
        self.overruns = s.overruns;
        self.tracking_error_m = s.output.tracking_error_m;
        self.event = EventCode::None as u32;
        self.event_seq = 0;
        match s.event {
            None => {}
            Some(RunnerEvent::Started { seq }) => {
                self.event = EventCode::Started as u32;
                self.event_seq = seq;
                self.last_started_seq = seq;
                self.last_started_stamp_ns = s.state.stamp_ns;
                self.last_settled_seq = 0;
            }
            Some(RunnerEvent::Settled { seq }) => {
                self.event = EventCode::Settled as u32;
                self.event_seq = seq;
                self.last_settled_seq = seq;
                self.settles += 1;
            }
            Some(RunnerEvent::Done { seq }) => {
                self.event = EventCode::Done as u32;
                self.event_seq = seq;
                self.last_done_seq = seq;
            }
            Some(RunnerEvent::Rejected { seq, reason }) => {
                self.event = EventCode::Rejected as u32;
                self.event_seq = seq;
                self.last_rejected_seq = seq;
                self.reject_code = reject_code(&reason);
            }
            Some(RunnerEvent::Fault { kind }) => {
                self.event = EventCode::Fault as u32;
                self.fault_kind = fault_code(kind);
                self.mode = ControlMode::Faulted as u32;
            }
        }
    }

    /// The mode.
    #[must_use]
    pub fn control_mode(&self) -> ControlMode {
        ControlMode::from_code(self.mode)
    }

    /// Whether trajectory `seq` has finished.
    #[must_use]
    pub fn is_done(&self, seq: u64) -> bool {
        seq != 0 && self.last_done_seq == seq
    }
}

/// A command to the control loop besides trajectories.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum ControlCommandKind {
    /// Stop at once; the arm is deactivated (it holds by its brakes / the sim's PD at rest).
    Stop = 1,
    /// Stop once idle and settled.
    StopWhenIdle = 2,
}

/// A command to the control loop.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("slp::ControlCommandMsg")]
pub struct ControlCommandMsg {
    /// Sender's sequence number.
    pub seq: u64,
    /// [`ControlCommandKind`] code.
    pub kind: u32,
    /// Padding, zero.
    pub reserved: u32,
}

impl ControlCommandMsg {
    /// A command.
    #[must_use]
    pub fn new(seq: u64, kind: ControlCommandKind) -> Self {
        Self {
            seq,
            kind: kind as u32,
            reserved: 0,
        }
    }

    /// The kind, `None` for an unknown code (ignored by the control node).
    #[must_use]
    pub fn command_kind(&self) -> Option<ControlCommandKind> {
        match self.kind {
            1 => Some(ControlCommandKind::Stop),
            2 => Some(ControlCommandKind::StopWhenIdle),
            _ => None,
        }
    }
}

/// One tracked box.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TrackedBox {
    /// Track id, stable between frames.
    pub id: u32,
    /// Pose on the table.
    pub pose: PlanarPose,
    /// Size (x, y, z), m.
    pub size_m: [f64; 3],
    /// When it was last seen, ns.
    pub stamp_ns: TimestampNs,
}

/// One tracked box on the wire.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("slp::TrackedBoxMsg")]
pub struct TrackedBoxMsg {
    /// Track id.
    pub id: u32,
    /// Padding, zero.
    pub reserved: u32,
    /// `[x_m, y_m, theta_rad]`.
    pub pose: [f64; 3],
    /// Size, m.
    pub size_m: [f64; 3],
    /// Last seen, ns.
    pub stamp_ns: u64,
}

impl From<TrackedBox> for TrackedBoxMsg {
    fn from(b: TrackedBox) -> Self {
        Self {
            id: b.id,
            reserved: 0,
            pose: [b.pose.x_m, b.pose.y_m, b.pose.theta_rad],
            size_m: b.size_m,
            stamp_ns: b.stamp_ns,
        }
    }
}

impl From<TrackedBoxMsg> for TrackedBox {
    fn from(b: TrackedBoxMsg) -> Self {
        Self {
            id: b.id,
            pose: PlanarPose::new(b.pose[0], b.pose[1], b.pose[2]),
            size_m: b.size_m,
            stamp_ns: b.stamp_ns,
        }
    }
}

/// The boxes perception sees, answering a [`PerceptionRequestMsg`] (or unsolicited, with
/// `request_seq` 0).
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("slp::ObjectListMsg")]
pub struct ObjectListMsg {
    /// Stamp of the frame the list comes from, ns.
    pub stamp_ns: u64,
    /// The request this answers (0 = none).
    pub request_seq: u64,
    /// Boxes used, at most [`MAX_OBJECTS`].
    pub count: u32,
    /// Padding, zero.
    pub reserved: u32,
    /// The boxes; only the first `count` count.
    pub objects: [TrackedBoxMsg; MAX_OBJECTS],
}

/// More boxes than an [`ObjectListMsg`] holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum ObjectListError {
    /// Too many boxes.
    #[error("an object list holds at most {max} boxes, got {count}")]
    TooMany {
        /// How many were given.
        count: usize,
        /// The capacity.
        max: usize,
    },
}

impl ObjectListMsg {
    /// The list of `boxes`.
    ///
    /// # Errors
    /// [`ObjectListError::TooMany`] past [`MAX_OBJECTS`].
    pub fn new(
        stamp_ns: TimestampNs,
        request_seq: u64,
        boxes: &[TrackedBox],
    ) -> Result<Self, ObjectListError> {
        if boxes.len() > MAX_OBJECTS {
            return Err(ObjectListError::TooMany {
                count: boxes.len(),
                max: MAX_OBJECTS,
            });
        }
        let mut m = Self {
            stamp_ns,
            request_seq,
            count: u32::try_from(boxes.len()).unwrap_or(0),
            ..Self::default()
        };
        for (dst, src) in m.objects.iter_mut().zip(boxes) {
            *dst = (*src).into();
        }
        Ok(m)
    }

    /// The boxes (a `count` past the capacity is cut to it).
    pub fn boxes(&self) -> impl Iterator<Item = TrackedBox> + '_ {
        let n = usize::try_from(self.count)
            .unwrap_or(MAX_OBJECTS)
            .min(MAX_OBJECTS);
        self.objects[..n].iter().map(|b| TrackedBox::from(*b))
    }
}

/// What perception is asked to do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum PerceptionRequestKind {
    /// Capture a frame, identify and track the boxes: answered by an [`ObjectListMsg`] with the
    /// same `seq` in `request_seq`, then a [`PerceptionAckMsg`].
    Observe = 1,
    /// Capture a frame, find the pusher's marker and keep the pair (image point, `point_m`) for
    /// the calibration: answered by a [`PerceptionAckMsg`] with the marker's image point.
    Marker = 2,
    /// Solve the calibration from the pairs kept so far (the last `held_out` of them held out):
    /// answered by a [`PerceptionAckMsg`] with the held-out residual.
    Calibrate = 3,
}

/// A request to perception, answered on [`PerceptionAckMsg`] (and [`ObjectListMsg`]).
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("slp::PerceptionRequestMsg")]
pub struct PerceptionRequestMsg {
    /// Request number (0 is reserved).
    pub seq: u64,
    /// When it was asked, ns.
    pub stamp_ns: u64,
    /// A [`PerceptionRequestKind`] code.
    pub kind: u32,
    /// [`PerceptionRequestKind::Calibrate`]: how many of the last pairs are held out.
    pub held_out: u32,
    /// Use no frame exposed before this time (the arm's clock, ns): the frame must show the
    /// world after the motion that preceded the request.
    pub not_before_ns: u64,
    /// [`PerceptionRequestKind::Marker`]: the pusher centre in the world, from forward
    /// kinematics of the measured joints, m.
    pub point_m: [f64; 3],
    /// [`PerceptionRequestKind::Observe`]: how many boxes are expected (0: any).
    pub expected: u32,
    /// Padding, zero.
    pub reserved: u32,
}

impl PerceptionRequestMsg {
    /// The kind, `None` for an unknown code.
    #[must_use]
    pub fn request_kind(&self) -> Option<PerceptionRequestKind> {
        match self.kind {
            1 => Some(PerceptionRequestKind::Observe),
            2 => Some(PerceptionRequestKind::Marker),
            3 => Some(PerceptionRequestKind::Calibrate),
            _ => None,
        }
    }
}

/// Perception's answer to a [`PerceptionRequestMsg`].
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("slp::PerceptionAckMsg")]
pub struct PerceptionAckMsg {
    /// The request answered.
    pub seq: u64,
    /// Stamp of the frame used, ns (0: none).
    pub frame_stamp_ns: u64,
    /// 1 when the request succeeded, 0 when it failed (see `code`).
    pub ok: u32,
    /// Why it failed: a [`perception_code`] value (0 when it succeeded).
    pub code: u32,
    /// [`PerceptionRequestKind::Marker`]: the marker's image point, px.
    pub image_px: [f64; 2],
    /// [`PerceptionRequestKind::Calibrate`]: the held-out residual, m;
    /// [`PerceptionRequestKind::Observe`]: the number of boxes seen.
    pub value: f64,
}

/// Failure codes of [`PerceptionAckMsg::code`].
pub mod perception_code {
    /// The request's kind is unknown.
    pub const UNKNOWN_REQUEST: u32 = 1;
    /// No frame arrived in time.
    pub const NO_FRAME: u32 = 2;
    /// The marker was not found.
    pub const NO_MARKER: u32 = 3;
    /// The calibration could not be solved (too few or degenerate points).
    pub const CALIBRATION_FAILED: u32 = 4;
    /// Observing before calibrating.
    pub const NOT_CALIBRATED: u32 = 5;
    /// The frame could not be processed.
    pub const BAD_FRAME: u32 = 6;
    /// Fewer boxes seen than expected.
    pub const BOX_MISSING: u32 = 7;
    /// The boxes of the first look do not match the lab file's.
    pub const NO_MATCH: u32 = 8;

    /// A sentence for a code.
    #[must_use]
    pub fn describe(code: u32) -> &'static str {
        match code {
            UNKNOWN_REQUEST => "unknown request kind",
            NO_FRAME => "no camera frame arrived in time",
            NO_MARKER => "the pusher's marker was not found in the frame",
            CALIBRATION_FAILED => "the calibration could not be solved",
            NOT_CALIBRATED => "observing before the camera was calibrated",
            BAD_FRAME => "the frame could not be processed",
            BOX_MISSING => "fewer boxes were seen than expected",
            NO_MATCH => "the boxes seen do not match the lab file's (the perception log says why)",
            _ => "unknown failure",
        }
    }
}

/// Simulator only: what the simulated camera sees (the truth of the world, published by the
/// control node over the simulator for the simulated camera to render; a real camera needs no
/// such topic). Never an input of the robot's side beyond the camera.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("slp::SimSceneMsg")]
pub struct SimSceneMsg {
    /// Simulated time, ns.
    pub stamp_ns: u64,
    /// Boxes used, at most [`MAX_OBJECTS`].
    pub count: u32,
    /// 1 when the pusher is drawn.
    pub has_pusher: u32,
    /// Box `i`: `[x_m, y_m, theta_rad, base_z_m]` (sizes are the scenario's).
    pub boxes: [[f64; 4]; MAX_OBJECTS],
    /// Pusher centre, world, m.
    pub pusher_m: [f64; 3],
    /// Pusher radius, m.
    pub pusher_radius_m: f64,
}

impl SimSceneMsg {
    /// The message of a simulator snapshot.
    #[must_use]
    pub fn from_tap(t: &slp_sim::TapScene) -> Self {
        let mut m = Self {
            stamp_ns: t.stamp_ns,
            count: u32::try_from(t.count.min(MAX_OBJECTS)).unwrap_or(0),
            has_pusher: 1,
            pusher_m: t.pusher_m,
            pusher_radius_m: t.pusher_radius_m,
            ..Self::default()
        };
        for (i, b) in m
            .boxes
            .iter_mut()
            .enumerate()
            .take(t.count.min(MAX_OBJECTS))
        {
            let p = t.poses[i];
            *b = [p.x_m, p.y_m, p.theta_rad, t.base_z_m[i]];
        }
        m
    }

    /// The camera's scene: box `i` of the message with the size of the scenario's box `i`
    /// (boxes beyond the scenario's are left out).
    #[must_use]
    pub fn to_scene(&self, scenario: &slp_sim::scenario::Scenario) -> slp_sim::Scene {
        let n = usize::try_from(self.count)
            .unwrap_or(0)
            .min(MAX_OBJECTS)
            .min(scenario.boxes.len());
        slp_sim::Scene {
            boxes: (0..n)
                .map(|i| {
                    let b = self.boxes[i];
                    slp_sim::camera::SceneBox {
                        pose: PlanarPose::new(b[0], b[1], b[2]),
                        size_m: scenario.boxes[i].size_m,
                        base_z_m: b[3],
                    }
                })
                .collect(),
            pusher: (self.has_pusher != 0).then(|| slp_sim::camera::ScenePusher {
                center_m: nalgebra::Vector3::new(
                    self.pusher_m[0],
                    self.pusher_m[1],
                    self.pusher_m[2],
                ),
                radius_m: self.pusher_radius_m,
            }),
            stamp_ns: self.stamp_ns,
        }
    }
}

/// Header of a camera frame; the pixels travel as the sample's slice payload (`[u8]`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("slp::FrameHeaderMsg")]
pub struct FrameHeaderMsg {
    /// Exposure stamp, ns.
    pub stamp_ns: u64,
    /// Frame number.
    pub seq: u64,
    /// Width, px.
    pub width_px: u32,
    /// Height, px.
    pub height_px: u32,
}

/// A frame's slice does not match its header.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum FrameError {
    /// Wrong number of bytes.
    #[error("a {width_px}x{height_px} frame needs {expected} bytes, got {got}")]
    Size {
        /// Width, px.
        width_px: u32,
        /// Height, px.
        height_px: u32,
        /// Bytes expected.
        expected: usize,
        /// Bytes given.
        got: usize,
    },
}

impl FrameHeaderMsg {
    /// The header of `frame`.
    #[must_use]
    pub fn of(frame: &GrayFrame, seq: u64) -> Self {
        Self {
            stamp_ns: frame.stamp_ns,
            seq,
            width_px: frame.width_px,
            height_px: frame.height_px,
        }
    }

    /// Bytes of the pixels.
    #[must_use]
    pub fn byte_len(&self) -> usize {
        usize::try_from(u64::from(self.width_px) * u64::from(self.height_px)).unwrap_or(usize::MAX)
    }

    /// Copies `pixels` into `frame` (reusing its buffer) after checking the size.
    ///
    /// # Errors
    /// [`FrameError::Size`] when the slice does not hold `width * height` bytes.
    pub fn to_frame(&self, pixels: &[u8], frame: &mut GrayFrame) -> Result<(), FrameError> {
        let expected = self.byte_len();
        if pixels.len() != expected {
            return Err(FrameError::Size {
                width_px: self.width_px,
                height_px: self.height_px,
                expected,
                got: pixels.len(),
            });
        }
        frame.width_px = self.width_px;
        frame.height_px = self.height_px;
        frame.stamp_ns = self.stamp_ns;
        frame.pixels.clear();
        frame.pixels.extend_from_slice(pixels);
        Ok(())
    }
}

/// The checker's answer to a trajectory: accepted (and queued for the control thread) or refused
/// before it reached the loop.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("slp::TrajectoryAckMsg")]
pub struct TrajectoryAckMsg {
    /// The trajectory's sequence number.
    pub seq: u64,
    /// 1 accepted, 0 refused.
    pub accepted: u32,
    /// Why it was refused: [`reject_code`], or 100 for a malformed message.
    pub reject_code: u32,
    /// Factor the check stretched the timeline by (accepted only).
    pub time_scale: f64,
    /// Duration after scaling, s (accepted only).
    pub duration_s: f64,
}

/// Where the control node's io thread spent a trajectory's time, published on
/// `slp/<instance>/trajectory/timing` ([`super::topics::TRAJECTORY_TIMING`]) right after its [`TrajectoryAckMsg`] (beside it rather
/// than in it, so the acknowledgement's layout stays what its readers know). Wall clock
/// (`CLOCK_MONOTONIC`, one per host, so comparable across processes), ns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("slp::TrajectoryTimingMsg")]
pub struct TrajectoryTimingMsg {
    /// The trajectory's sequence number.
    pub seq: u64,
    /// When the io thread took it from its subscriber.
    pub received_ns: u64,
    /// When the decode and `check_trajectory` ended.
    pub checked_ns: u64,
    /// When the checked trajectory was in the control thread's queue (0 when refused).
    pub handed_ns: u64,
    /// When its acknowledgement had been sent.
    pub acked_ns: u64,
    /// 1 accepted, 0 refused.
    pub accepted: u32,
    /// Zero (the size stays a multiple of 8 with no implicit padding).
    pub reserved: u32,
}
