//! The iceoryx2 services that link the slp nodes: the payloads ([`messages`]), every topic as a
//! typed constant (service path, quality of service and payload type: [`topics`]), service
//! names under one root, the wake-up events beside the topics ([`events`]), and the control
//! thread's [`CommandSource`] / [`StatusSink`] over iceoryx2 ports ([`ports`]).
//!
//! Every service of one stack lives under `slp/<instance>/...`, so two stacks on one host (two
//! runs, two parallel tests) never share a service: pick a different instance name.
//!
//! Ports are of [`Svc`] = `ipc_threadsafe::Service`: the control thread's ports must be `Send`
//! (the [`CommandSource`] and [`StatusSink`] traits say so). Each port operation takes a
//! process-local mutex that only its owning thread ever takes, so it is uncontended: an atomic
//! compare-and-swap, no system call, no waiting.
//!
//! [`CommandSource`]: slp_control::runner::CommandSource
//! [`StatusSink`]: slp_control::runner::StatusSink

pub mod events;
pub mod frames;
pub mod messages;
pub mod ports;
pub mod shutdown;
pub mod topics;

use std::fmt::Debug;
use std::time::{Duration, Instant};

use iceoryx2::node::Node;
use iceoryx2::prelude::{
    NodeBuilder, NodeName, ServiceName, SignalHandlingMode, ZeroCopySend, ipc_threadsafe,
};
use iceoryx2::service::port_factory::publish_subscribe;

pub use shutdown::Shutdown;

/// The iceoryx2 service flavour of every slp port.
pub type Svc = ipc_threadsafe::Service;

/// An open publish-subscribe service of payload `T` (no user header).
pub type Service<T> = publish_subscribe::PortFactory<Svc, T, ()>;

pub use topics::Topic;

/// What can go wrong setting up or using the services.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum IpcError {
    /// The instance name cannot be part of a service name.
    #[error("instance name {instance:?} is not usable: use 1 to 64 characters of [A-Za-z0-9_-]")]
    InstanceName {
        /// The name given.
        instance: String,
    },
    /// The iceoryx2 node could not be created.
    #[error("cannot create the iceoryx2 node {node}: {message}")]
    Node {
        /// Node name.
        node: String,
        /// iceoryx2's error.
        message: String,
    },
    /// A service could not be opened or created.
    #[error("cannot open or create the service {service}: {message}")]
    Service {
        /// Service name.
        service: String,
        /// iceoryx2's error.
        message: String,
    },
    /// A port could not be created.
    #[error("cannot create a {port} on {service}: {message}")]
    Port {
        /// Which port.
        port: &'static str,
        /// Service name.
        service: String,
        /// iceoryx2's error.
        message: String,
    },
    /// Sending failed.
    #[error("cannot send on {service}: {message}")]
    Send {
        /// Service name.
        service: String,
        /// iceoryx2's error.
        message: String,
    },
    /// Receiving failed.
    #[error("cannot receive on {service}: {message}")]
    Receive {
        /// Service name.
        service: String,
        /// iceoryx2's error.
        message: String,
    },
    /// A peer did not appear in time.
    #[error("waited {waited_s:.1} s for {what}; is it running with --instance {instance}?")]
    PeerTimeout {
        /// What was awaited.
        what: String,
        /// The instance.
        instance: String,
        /// How long, s.
        waited_s: f64,
    },
    /// A shutdown was requested (signal or caller) while waiting.
    #[error("shut down while waiting for {what}")]
    ShutDown {
        /// What was awaited.
        what: String,
    },
}

/// Gives iceoryx2 its log level: errors only unless the binary asked for more
/// ([`crate::runtime::logs::set_iceoryx2_level`]; it warns about its missing config file
/// otherwise); `IOX2_LOG_LEVEL` in the environment overrides it.
pub fn quiet_iceoryx2_logs() {
    crate::runtime::logs::apply_iceoryx2_level();
}

/// The topics of one stack, untyped: what a recording's channels are keyed by. Ports are opened
/// from the typed constants of [`topics`], built from these.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TopicKind {
    /// [`messages::JointStateMsg`], from control, every tick.
    JointState,
    /// [`messages::ToolPoseMsg`], from control, every tick.
    ToolPose,
    /// [`messages::ControlStatusMsg`], from control, every tick.
    ControlStatus,
    /// [`messages::ControlCommandMsg`], to control.
    ControlCommand,
    /// [`messages::TrajectoryMsg`], from the planner to control.
    Trajectory,
    /// [`messages::TrajectoryAckMsg`], from control's checker: accepted or refused, and why.
    TrajectoryAck,
    /// [`messages::ObjectListMsg`], from perception.
    Objects,
    /// [`messages::PerceptionRequestMsg`], to perception.
    PerceptionRequest,
    /// [`messages::PerceptionAckMsg`], from perception.
    PerceptionAck,
    /// [`messages::SimSceneMsg`], from the control node over the simulator (sim only).
    SimScene,
    /// Camera frames: [`messages::FrameHeaderMsg`] header and `[u8]` pixels, from perception.
    CameraFrame,
    /// Benchmark ping (bench only).
    BenchPing,
    /// Benchmark pong (bench only).
    BenchPong,
}

impl TopicKind {
    /// The path below the instance root.
    #[must_use]
    pub const fn path(self) -> &'static str {
        match self {
            Self::JointState => "joint_state",
            Self::ToolPose => "tool_pose",
            Self::ControlStatus => "control/status",
            Self::ControlCommand => "control/command",
            Self::Trajectory => "trajectory",
            Self::TrajectoryAck => "trajectory/ack",
            Self::Objects => "objects",
            Self::PerceptionRequest => "perception/request",
            Self::PerceptionAck => "perception/ack",
            Self::SimScene => "sim/scene",
            Self::CameraFrame => "camera/frame",
            Self::BenchPing => "bench/ping",
            Self::BenchPong => "bench/pong",
        }
    }

    /// The quality of service every opener of this topic uses (they must agree).
    #[must_use]
    pub const fn qos(self) -> Qos {
        match self {
            // State: late joiners get the newest; a slow reader loses the oldest.
            // Joint states: room for a subscriber that needs every one of them (the mission's
            // force estimate over a push, which must not depend on when its thread ran): a
            // fifth of a second of a lockstep loop running ten times faster than real time.
            Self::JointState => Qos {
                history: 1,
                buffer: JOINT_STATE_BUFFER,
            },
            // Statuses: a burst from the io thread after a long iteration must not push a
            // Started or Done out before a polling reader sees it.
            Self::ControlStatus => Qos {
                history: 1,
                buffer: 16,
            },
            Self::ToolPose | Self::Objects => Qos {
                history: 1,
                buffer: 4,
            },
            Self::SimScene => Qos {
                history: 1,
                buffer: 4,
            },
            Self::TrajectoryAck | Self::PerceptionAck => Qos {
                history: 1,
                buffer: 8,
            },
            // Commands are not replayed to a node that starts later.
            Self::ControlCommand | Self::Trajectory | Self::PerceptionRequest => Qos {
                history: 0,
                buffer: 8,
            },
            Self::CameraFrame => Qos {
                history: 1,
                buffer: 2,
            },
            Self::BenchPing | Self::BenchPong => Qos {
                history: 0,
                buffer: 1,
            },
        }
    }
}

/// Subscriber buffer of the joint-state topic, samples.
pub const JOINT_STATE_BUFFER: usize = 2048;

/// History and subscriber buffer of a topic.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// Samples a new subscriber receives on connecting.
    pub history: usize,
    /// Samples a subscriber holds before the oldest is overwritten.
    pub buffer: usize,
}

/// Most publishers, subscribers and nodes per service.
pub(crate) const MAX_PUBLISHERS: usize = 4;
pub(crate) const MAX_SUBSCRIBERS: usize = 16;
pub(crate) const MAX_NODES: usize = 32;

/// The service names of one stack: `slp/<instance>/<topic>`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Names {
    instance: String,
}

impl Names {
    /// The default instance of `slp run` and `slp node`.
    pub const DEFAULT_INSTANCE: &'static str = "default";

    /// Names under `slp/<instance>`.
    ///
    /// # Errors
    /// [`IpcError::InstanceName`] unless the name is 1 to 64 characters of `[A-Za-z0-9_-]`.
    pub fn new(instance: &str) -> Result<Self, IpcError> {
        let ok = !instance.is_empty()
            && instance.len() <= 64
            && instance
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
        if !ok {
            return Err(IpcError::InstanceName {
                instance: instance.to_owned(),
            });
        }
        Ok(Self {
            instance: instance.to_owned(),
        })
    }

    /// The instance name.
    #[must_use]
    pub fn instance(&self) -> &str {
        &self.instance
    }

    /// The full name of `topic`, as text.
    #[must_use]
    pub fn path(&self, topic: impl ServicePath) -> String {
        format!("slp/{}/{}", self.instance, topic.service_path())
    }

    /// The iceoryx2 service name of `topic`.
    ///
    /// # Errors
    /// [`IpcError::Service`] if iceoryx2 refuses the name (it cannot for a valid instance).
    pub fn service(&self, topic: impl ServicePath) -> Result<ServiceName, IpcError> {
        let path = self.path(topic);
        ServiceName::new(&path).map_err(|e| IpcError::Service {
            service: path,
            message: format!("{e:?}"),
        })
    }
}

/// What names a service below `slp/<instance>/`: a typed [`Topic`] or its [`TopicKind`].
pub trait ServicePath {
    /// The path below `slp/<instance>/`.
    fn service_path(&self) -> &'static str;
}

impl ServicePath for TopicKind {
    fn service_path(&self) -> &'static str {
        self.path()
    }
}

impl<T: ?Sized> ServicePath for Topic<T> {
    fn service_path(&self) -> &'static str {
        self.path()
    }
}

/// Creates an iceoryx2 node named `slp-<role>-<instance>`, without iceoryx2's own signal
/// handling (slp installs its own, see [`shutdown`]), after removing what dead nodes left behind.
///
/// # Errors
/// [`IpcError::Node`].
pub fn create_node(names: &Names, role: &str) -> Result<Node<Svc>, IpcError> {
    quiet_iceoryx2_logs();
    let node_name = format!("slp-{role}-{}", names.instance());
    let name = NodeName::new(&node_name).map_err(|e| IpcError::Node {
        node: node_name.clone(),
        message: format!("{e:?}"),
    })?;
    let node = NodeBuilder::new()
        .name(&name)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(|e| IpcError::Node {
            node: node_name.clone(),
            message: e.to_string(),
        })?;
    // Creation already cleans dead nodes by default; do it explicitly in case a config turned
    // that off, so a SIGKILLed run never blocks the next.
    let _ = node.try_cleanup_dead_nodes();
    Ok(node)
}

/// Nodes of this instance whose process died without cleaning up (their shared memory is still
/// there until a node's start-up or [`Node::try_cleanup_dead_nodes`] removes it).
///
/// # Errors
/// [`IpcError::Node`] when the node list cannot be read.
pub fn dead_nodes(names: &Names) -> Result<usize, IpcError> {
    use iceoryx2::node::{NodeState, NodeView};
    let suffix = format!("-{}", names.instance());
    let mut dead = 0;
    Node::<Svc>::list(iceoryx2::config::Config::global_config(), |state| {
        if let NodeState::Dead(view) = state
            && view
                .details()
                .as_ref()
                .is_some_and(|d| d.name().as_str().ends_with(&suffix))
        {
            dead += 1;
        }
        iceoryx2::prelude::CallbackProgression::Continue
    })
    .map_err(|e| IpcError::Node {
        node: format!("(listing nodes of {})", names.instance()),
        message: e.to_string(),
    })?;
    Ok(dead)
}

/// Opens (or creates) the publish-subscribe service of `topic` with its [`Qos`].
///
/// # Errors
/// [`IpcError::Service`].
pub fn open_topic<T: Debug + ZeroCopySend + 'static>(
    node: &Node<Svc>,
    names: &Names,
    topic: Topic<T>,
) -> Result<Service<T>, IpcError> {
    open_topic_path(node, names, topic.path(), topic.qos())
}

/// Opens (or creates) the publish-subscribe service `slp/<instance>/<path>` with `qos`.
///
/// # Errors
/// [`IpcError::Service`].
pub fn open_topic_path<T: Debug + ZeroCopySend + 'static>(
    node: &Node<Svc>,
    names: &Names,
    path: &str,
    qos: Qos,
) -> Result<Service<T>, IpcError> {
    let full = format!("slp/{}/{path}", names.instance());
    let name = ServiceName::new(&full).map_err(|e| IpcError::Service {
        service: full.clone(),
        message: format!("{e:?}"),
    })?;
    node.service_builder(&name)
        .publish_subscribe::<T>()
        .history_size(qos.history)
        .subscriber_max_buffer_size(qos.buffer)
        .enable_safe_overflow(true)
        .max_publishers(MAX_PUBLISHERS)
        .max_subscribers(MAX_SUBSCRIBERS)
        .max_nodes(MAX_NODES)
        .open_or_create()
        .map_err(|e| IpcError::Service {
            service: full,
            message: format!("{e:?}"),
        })
}

pub use events::open_event;

/// Sends `value` without waiting; false on failure.
///
/// # Real-time
/// Allocates: iceoryx2 0.10 heap-allocates per loaned sample (see [`ports::Preloaned`]), so
/// the control thread never calls this; its io thread does.
pub fn send_now<T: Debug + ZeroCopySend + Copy + 'static>(
    p: &iceoryx2::port::publisher::Publisher<Svc, T, ()>,
    value: T,
) -> bool {
    match p.loan_uninit() {
        Ok(sample) => sample.write_payload(value).send().is_ok(),
        Err(_) => false,
    }
}

/// Polls `ready` every `poll` until it is true, the timeout passes or a shutdown is requested.
/// For waiting on peers at start-up, never on the control thread.
///
/// # Errors
/// [`IpcError::PeerTimeout`] after `timeout`, [`IpcError::ShutDown`] on a shutdown.
pub fn wait_until(
    names: &Names,
    what: &str,
    timeout: Duration,
    shutdown: &Shutdown,
    mut ready: impl FnMut() -> bool,
) -> Result<(), IpcError> {
    let start = Instant::now();
    let poll = Duration::from_millis(2);
    loop {
        if ready() {
            return Ok(());
        }
        if shutdown.is_requested() {
            return Err(IpcError::ShutDown {
                what: what.to_owned(),
            });
        }
        if start.elapsed() >= timeout {
            return Err(IpcError::PeerTimeout {
                what: what.to_owned(),
                instance: names.instance().to_owned(),
                waited_s: start.elapsed().as_secs_f64(),
            });
        }
        std::thread::sleep(poll);
    }
}
