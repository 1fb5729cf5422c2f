//! The control thread's ports: [`IpcCommands`] (a [`CommandSource`]) and [`IpcStatus`] (a
//! [`StatusSink`]), plus the checker's acknowledgement message.
//!
//! Trajectories do not reach the control thread straight from shared memory: a
//! [`TrajectoryMsg`](super::messages::TrajectoryMsg) must first pass `check_trajectory`, which
//! solves IK along the whole path and takes milliseconds. The control node's checker thread does
//! that and hands the [`CheckedTrajectory`](slp_control::controller::CheckedTrajectory) over a
//! bounded lock-free channel that [`IpcCommands`] drains together with the iceoryx2 command
//! subscriber.
//!
//! Statuses do not leave the control thread straight into shared memory either: in iceoryx2 0.10
//! every `Publisher::loan_uninit` heap-allocates a small shared-state block for the sample (see
//! `ChunkMutSharedState::new`), and the control thread allocates nothing. So the control thread's
//! sink is [`RelayedStatus`] (a lock-free `try_send` of the plain status into a bounded channel)
//! and a relay thread publishes through [`IpcStatus`]. Receiving does not allocate, so commands
//! come straight from an iceoryx2 subscriber. `tests/ipc_rt_alloc.rs` holds both facts.

use std::mem::MaybeUninit;
use std::time::Duration;

use crossbeam_channel::{Receiver, Sender, TryRecvError, TrySendError};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::ZeroCopySend;
use iceoryx2::sample_mut_uninit::SampleMutUninit;
use slp_control::kinematics::Kinematics;
use slp_control::runner::{CommandSource, RunnerCommand, RunnerStatus, StatusSink};

use super::messages::{
    ControlCommandKind, ControlCommandMsg, ControlMode, ControlStatusMsg, JointStateMsg,
    ToolPoseMsg,
};
use super::{IpcError, Names, Shutdown, Svc, TopicKind, open_topic};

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
    /// Why it was refused: [`super::messages::reject_code`], or 100 for a malformed message.
    pub reject_code: u32,
    /// Factor the check stretched the timeline by (accepted only).
    pub time_scale: f64,
    /// Duration after scaling, s (accepted only).
    pub duration_s: f64,
}

/// Wire code of a malformed trajectory message in [`TrajectoryAckMsg::reject_code`].
pub const REJECT_MALFORMED: u32 = 100;

/// The control thread's command source: checked trajectories from the control node's checker
/// and [`ControlCommandMsg`]s from any process; a requested shutdown reads as
/// [`RunnerCommand::Stop`].
///
/// # Real-time
/// `poll` allocates nothing and never waits: two atomic loads, a lock-free `try_recv`, and an
/// iceoryx2 `receive` (lock-free queue in shared memory, behind the uncontended port mutex).
pub struct IpcCommands {
    checked: Receiver<RunnerCommand>,
    commands: Subscriber<Svc, ControlCommandMsg, ()>,
    shutdown: Shutdown,
    stop_sent: bool,
    /// Receive errors seen (the loop carries on without the command).
    pub receive_errors: u64,
}

impl IpcCommands {
    /// Subscribes to the command topic of `names`.
    ///
    /// # Errors
    /// [`IpcError`] when the service or the subscriber cannot be created.
    pub fn new(
        node: &iceoryx2::node::Node<Svc>,
        names: &Names,
        checked: Receiver<RunnerCommand>,
        shutdown: Shutdown,
    ) -> Result<Self, IpcError> {
        let topic = TopicKind::ControlCommand;
        let service = open_topic::<ControlCommandMsg>(node, names, topic)?;
        let commands = service
            .subscriber_builder()
            .buffer_size(topic.qos().buffer)
            .create()
            .map_err(|e| IpcError::Port {
                port: "subscriber",
                service: names.path(topic),
                message: e.to_string(),
            })?;
        Ok(Self {
            checked,
            commands,
            shutdown,
            stop_sent: false,
            receive_errors: 0,
        })
    }
}

impl CommandSource for IpcCommands {
    fn poll(&mut self) -> Option<RunnerCommand> {
        if !self.stop_sent && self.shutdown.is_requested() {
            self.stop_sent = true;
            return Some(RunnerCommand::Stop);
        }
        if let Ok(c) = self.checked.try_recv() {
            return Some(c);
        }
        loop {
            match self.commands.receive() {
                Ok(Some(sample)) => match sample.payload().command_kind() {
                    Some(ControlCommandKind::Stop) => return Some(RunnerCommand::Stop),
                    Some(ControlCommandKind::StopWhenIdle) => {
                        return Some(RunnerCommand::StopWhenIdle);
                    }
                    // An unknown command from a newer peer: skip it.
                    None => {}
                },
                Ok(None) => return None,
                Err(_) => {
                    self.receive_errors += 1;
                    return None;
                }
            }
        }
    }
}

/// Publishes control statuses: every status becomes a [`JointStateMsg`], a [`ToolPoseMsg`]
/// (forward kinematics of the measured joints) and a [`ControlStatusMsg`].
///
/// # Real-time
/// `publish` never waits (the services overwrite a slow subscriber's oldest sample instead of
/// blocking) but allocates one small block per sample inside iceoryx2 0.10: run it on the relay
/// thread ([`StatusRelay`]), not on the control thread.
pub struct IpcStatus {
    joint: Preloaned<Svc, JointStateMsg>,
    tool: Preloaned<Svc, ToolPoseMsg>,
    status: Preloaned<Svc, ControlStatusMsg>,
    kin: Kinematics,
    last: ControlStatusMsg,
    last_status: Option<RunnerStatus>,
    /// Send errors seen.
    pub send_errors: u64,
}

fn publisher<T: std::fmt::Debug + ZeroCopySend + Copy + 'static>(
    node: &iceoryx2::node::Node<Svc>,
    names: &Names,
    topic: TopicKind,
) -> Result<Publisher<Svc, T, ()>, IpcError> {
    open_topic::<T>(node, names, topic)?
        .publisher_builder()
        .create()
        .map_err(|e| IpcError::Port {
            port: "publisher",
            service: names.path(topic),
            message: e.to_string(),
        })
}

/// Sends `value` without waiting; false on failure.
///
/// # Real-time
/// No allocation: the sample is loaned from the publisher's preallocated pool.
pub fn send_now<T: std::fmt::Debug + ZeroCopySend + Copy + 'static>(
    p: &Publisher<Svc, T, ()>,
    value: T,
) -> bool {
    match p.loan_uninit() {
        Ok(sample) => sample.write_payload(value).send().is_ok(),
        Err(_) => false,
    }
}

/// A publisher that keeps its next sample loaned, so a send is write-and-send and the loan
/// (a heap allocation and, for `ipc_threadsafe`, the port mutex in iceoryx2 0.10) happens after
/// the sample has left, off the latency path.
///
/// # Real-time
/// `send` allocates (the next loan): not for the control thread.
pub struct Preloaned<
    S: iceoryx2::service::Service,
    T: std::fmt::Debug + ZeroCopySend + Copy + 'static,
> {
    publisher: Publisher<S, T, ()>,
    next: Option<SampleMutUninit<S, MaybeUninit<T>, ()>>,
}

impl<S: iceoryx2::service::Service, T: std::fmt::Debug + ZeroCopySend + Copy + 'static>
    Preloaned<S, T>
{
    /// Wraps `publisher` and loans its first sample.
    #[must_use]
    pub fn new(publisher: Publisher<S, T, ()>) -> Self {
        let next = publisher.loan_uninit().ok();
        Self { publisher, next }
    }

    /// Sends `value` without waiting; false on failure.
    pub fn send(&mut self, value: T) -> bool {
        let sample = match self.next.take() {
            Some(s) => s,
            None => match self.publisher.loan_uninit() {
                Ok(s) => s,
                Err(_) => return false,
            },
        };
        let ok = sample.write_payload(value).send().is_ok();
        self.next = self.publisher.loan_uninit().ok();
        ok
    }

    /// The publisher.
    #[must_use]
    pub fn publisher(&self) -> &Publisher<S, T, ()> {
        &self.publisher
    }
}

impl IpcStatus {
    /// Creates the three publishers of `names`; `kin` computes the tool pose.
    ///
    /// # Errors
    /// [`IpcError`] when a service or publisher cannot be created.
    pub fn new(
        node: &iceoryx2::node::Node<Svc>,
        names: &Names,
        kin: Kinematics,
    ) -> Result<Self, IpcError> {
        Ok(Self {
            joint: Preloaned::new(publisher(node, names, TopicKind::JointState)?),
            tool: Preloaned::new(publisher(node, names, TopicKind::ToolPose)?),
            status: Preloaned::new(publisher(node, names, TopicKind::ControlStatus)?),
            kin,
            last: ControlStatusMsg::default(),
            last_status: None,
            send_errors: 0,
        })
    }

    /// The last status published.
    #[must_use]
    pub fn last(&self) -> &ControlStatusMsg {
        &self.last
    }

    /// Publishes the last status again, without its event. A late subscriber receives a
    /// topic's history only when the publisher next updates its connections, which it does when
    /// it sends: while the loop is not ticking (lockstep, waiting for the first trajectory) a
    /// periodic heartbeat is what lets a peer that starts later see the arm.
    pub fn heartbeat(&mut self) -> bool {
        match self.last_status {
            Some(mut s) => {
                s.event = None;
                self.publish(&s)
            }
            None => false,
        }
    }

    /// Publishes the final status: the loop has ended in `mode` (stopped or faulted).
    pub fn finish(&mut self, mode: ControlMode) -> bool {
        self.last.mode = mode as u32;
        self.last.event = super::messages::EventCode::None as u32;
        self.last.active_seq = 0;
        self.status.send(self.last)
    }
}

impl StatusSink for IpcStatus {
    fn publish(&mut self, s: &RunnerStatus) -> bool {
        self.last.update(s);
        self.last_status = Some(*s);
        let mut tool =
            ToolPoseMsg::from_pose(s.state.stamp_ns, &self.kin.pusher_pose(&s.state.q_rad));
        let r = s.output.reference_m;
        tool.reference_m = [r.x, r.y, r.z];
        tool.tracking_error_m = s.output.tracking_error_m;
        let ok = self.joint.send(JointStateMsg::from_state(&s.state, s.tick))
            & self.tool.send(tool)
            & self.status.send(self.last);
        if !ok {
            self.send_errors += 1;
        }
        ok
    }
}

/// The control thread's status sink: hands each status to the [`StatusRelay`] thread.
///
/// # Real-time
/// `publish` is a `try_send` on a bounded array channel whose receiver never blocks (it polls),
/// so no waker is ever taken: no allocation, no lock, no system call. A full channel drops the
/// status (the runner counts it).
pub struct RelayedStatus {
    tx: Sender<RunnerStatus>,
}

impl StatusSink for RelayedStatus {
    fn publish(&mut self, status: &RunnerStatus) -> bool {
        !matches!(self.tx.try_send(*status), Err(TrySendError::Full(_)))
    }
}

/// The relay thread's half: drains the channel into an [`IpcStatus`].
pub struct StatusRelay {
    rx: Receiver<RunnerStatus>,
    out: IpcStatus,
}

/// A relay pair: the control thread's sink and the relay's end, with room for `capacity`
/// statuses.
#[must_use]
pub fn status_relay(out: IpcStatus, capacity: usize) -> (RelayedStatus, StatusRelay) {
    let (tx, rx) = crossbeam_channel::bounded(capacity.max(1));
    (RelayedStatus { tx }, StatusRelay { rx, out })
}

impl StatusRelay {
    /// Publishes everything pending; returns false once the control thread's sink is gone and
    /// the channel is empty.
    pub fn drain(&mut self) -> bool {
        self.drain_with(|_| {})
    }

    /// As [`StatusRelay::drain`], showing each status to `seen` after publishing it.
    pub fn drain_with(&mut self, mut seen: impl FnMut(&RunnerStatus)) -> bool {
        loop {
            match self.rx.try_recv() {
                Ok(s) => {
                    let _ = self.out.publish(&s);
                    seen(&s);
                }
                Err(TryRecvError::Empty) => return true,
                Err(TryRecvError::Disconnected) => return false,
            }
        }
    }

    /// Publishes the last status again, without its event ([`IpcStatus::heartbeat`]).
    pub fn heartbeat(&mut self) -> bool {
        self.out.heartbeat()
    }

    /// Publishes `status` directly (for the state before the loop starts).
    pub fn publish_now(&mut self, status: &RunnerStatus) -> bool {
        self.out.publish(status)
    }

    /// The publisher, for the final status.
    #[must_use]
    pub fn into_publisher(self) -> IpcStatus {
        self.out
    }

    /// Drains every `poll` until the sink is dropped, then returns the publisher for the final
    /// status. Polls rather than blocks so the control thread's `try_send` never has a waiter to
    /// wake.
    #[must_use]
    pub fn run(mut self, poll: Duration) -> IpcStatus {
        while self.drain() {
            std::thread::sleep(poll);
        }
        self.out
    }
}
