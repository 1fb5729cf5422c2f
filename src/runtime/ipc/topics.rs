//! Every publish-subscribe service of a stack as a typed constant: its path below
//! `slp/<instance>/`, its quality of service and its payload type. The nodes, the recorder and
//! the replay open their ports from these, so a service's name and its payload cannot drift
//! apart: `open_topic(node, names, topics::JOINT_STATE)` is a service of `JointStateMsg`.

use std::marker::PhantomData;

use super::messages::{
    ControlCommandMsg, ControlStatusMsg, JointStateMsg, ObjectListMsg, PerceptionAckMsg,
    PerceptionRequestMsg, SimSceneMsg, ToolPoseMsg, TrajectoryAckMsg, TrajectoryMsg,
    TrajectoryTimingMsg,
};
use super::{Qos, TopicKind};

/// A service of payload `T`: its path below `slp/<instance>/` and its quality of service.
pub struct Topic<T: ?Sized> {
    path: &'static str,
    qos: Qos,
    payload: PhantomData<fn() -> T>,
}

impl<T: ?Sized> Topic<T> {
    /// The topic `kind` (its path and QoS).
    #[must_use]
    pub const fn of(kind: TopicKind) -> Self {
        Self::new(kind.path(), kind.qos())
    }

    /// A topic at `path` with `qos`.
    #[must_use]
    pub const fn new(path: &'static str, qos: Qos) -> Self {
        Self {
            path,
            qos,
            payload: PhantomData,
        }
    }

    /// The path below `slp/<instance>/`.
    #[must_use]
    pub const fn path(&self) -> &'static str {
        self.path
    }

    /// The quality of service every opener uses.
    #[must_use]
    pub const fn qos(&self) -> Qos {
        self.qos
    }
}

impl<T: ?Sized> Clone for Topic<T> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<T: ?Sized> Copy for Topic<T> {}

impl<T: ?Sized> std::fmt::Debug for Topic<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Topic")
            .field("path", &self.path)
            .field("payload", &std::any::type_name::<T>())
            .finish()
    }
}

/// Joint states, from control, every tick.
pub const JOINT_STATE: Topic<JointStateMsg> = Topic::of(TopicKind::JointState);
/// Pusher poses, from control, every tick.
pub const TOOL_POSE: Topic<ToolPoseMsg> = Topic::of(TopicKind::ToolPose);
/// The control loop's status, every tick.
pub const CONTROL_STATUS: Topic<ControlStatusMsg> = Topic::of(TopicKind::ControlStatus);
/// Commands to the control loop.
pub const CONTROL_COMMAND: Topic<ControlCommandMsg> = Topic::of(TopicKind::ControlCommand);
/// Trajectories, from the planner to control.
pub const TRAJECTORY: Topic<TrajectoryMsg> = Topic::of(TopicKind::Trajectory);
/// Control's checker's answers to trajectories.
pub const TRAJECTORY_ACK: Topic<TrajectoryAckMsg> = Topic::of(TopicKind::TrajectoryAck);
/// Where control's io thread spent a trajectory's time (a diagnostic beside the answers, with
/// their quality of service; not recorded).
pub const TRAJECTORY_TIMING: Topic<TrajectoryTimingMsg> = Topic::new(
    "trajectory/timing",
    Qos {
        history: 1,
        buffer: 8,
    },
);
/// The boxes perception sees, by id.
pub const OBJECTS: Topic<ObjectListMsg> = Topic::of(TopicKind::Objects);
/// Requests to perception.
pub const PERCEPTION_REQUEST: Topic<PerceptionRequestMsg> = Topic::of(TopicKind::PerceptionRequest);
/// Perception's answers.
pub const PERCEPTION_ACK: Topic<PerceptionAckMsg> = Topic::of(TopicKind::PerceptionAck);
/// The simulator's scene for the simulated camera (simulator only).
pub const SIM_SCENE: Topic<SimSceneMsg> = Topic::of(TopicKind::SimScene);
/// Camera frames: a [`super::messages::FrameHeaderMsg`] user header and the pixels.
pub const CAMERA_FRAME: Topic<[u8]> = Topic::of(TopicKind::CameraFrame);
/// The simulated lab's camera: frames rendered by `slp sim serve` for the mission's perception
/// node in another process (header and pixels as on [`CAMERA_FRAME`]; stamps on
/// `CLOCK_MONOTONIC`, as a lab camera's). History 1: a late subscriber gets the newest frame.
pub const LAB_CAMERA: Topic<[u8]> = Topic::new(
    "lab/camera",
    Qos {
        history: 1,
        buffer: 2,
    },
);
