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

use crossbeam_channel::{Receiver, Sender, TryRecvError, TrySendError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::ZeroCopySend;
use iceoryx2::sample_mut::SampleMut;
use slp_control::kinematics::Kinematics;
use slp_control::runner::{CommandSource, RunnerCommand, RunnerStatus, StatusSink};

use super::events::{RelayWake, notifier};
use super::messages::{
    ControlCommandKind, ControlCommandMsg, ControlMode, ControlStatusMsg, JointStateMsg,
    ToolPoseMsg,
};
use super::{IpcError, Names, Shutdown, Svc, Topic, open_topic, topics};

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
        let topic = topics::CONTROL_COMMAND;
        let service = open_topic(node, names, topic)?;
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
    /// The readers' wake-ups beside the three topics.
    wakes: [Notifier<Svc>; 3],
    /// Samples sent since the last [`IpcStatus::notify`].
    unnotified: bool,
    kin: Kinematics,
    last: ControlStatusMsg,
    last_status: Option<RunnerStatus>,
    /// Send errors seen.
    pub send_errors: u64,
}

fn publisher<T: std::fmt::Debug + ZeroCopySend + Copy + 'static>(
    node: &iceoryx2::node::Node<Svc>,
    names: &Names,
    topic: Topic<T>,
) -> Result<Publisher<Svc, T, ()>, IpcError> {
    open_topic(node, names, topic)?
        .publisher_builder()
        .create()
        .map_err(|e| IpcError::Port {
            port: "publisher",
            service: names.path(topic),
            message: e.to_string(),
        })
}

/// A publisher that keeps its next sample loaned and already written, so a send touches only
/// what changes: the loan (a heap allocation and, for `ipc_threadsafe`, the port mutex in
/// iceoryx2 0.10) and the copy of the bulk of the message happen after the previous sample has
/// left, off the latency path.
///
/// - [`Preloaned::send`] writes a whole value into the loaned sample and sends it.
/// - [`Preloaned::send_with`] lets a closure change the loaned sample in place (it holds the
///   template, see [`Preloaned::with_template`]) and sends it: a message whose bulk is known
///   ahead and whose few fields (a sequence number, a stamp) are set at the last moment costs
///   those fields' writes on the latency path, not the whole copy.
///
/// # Real-time
/// `send` and `send_with` allocate (the next loan): not for the control thread.
pub struct Preloaned<
    S: iceoryx2::service::Service,
    T: std::fmt::Debug + ZeroCopySend + Copy + 'static,
> {
    publisher: Publisher<S, T, ()>,
    next: Option<SampleMut<S, T, ()>>,
    template: T,
}

impl<S: iceoryx2::service::Service, T: std::fmt::Debug + ZeroCopySend + Copy + 'static>
    Preloaned<S, T>
{
    /// Wraps `publisher`; every loaned sample starts as `template`.
    #[must_use]
    pub fn with_template(publisher: Publisher<S, T, ()>, template: T) -> Self {
        let mut p = Self {
            publisher,
            next: None,
            template,
        };
        p.reload();
        p
    }

    /// Loans the next sample and writes the template into it.
    fn reload(&mut self) {
        self.next = self
            .publisher
            .loan_uninit()
            .ok()
            .map(|s| s.write_payload(self.template));
    }

    /// Sends the loaned sample after `fill` has changed it in place (it starts as the
    /// template); false on failure.
    pub fn send_with(&mut self, fill: impl FnOnce(&mut T)) -> bool {
        let mut sample = match self.next.take() {
            Some(s) => s,
            None => match self.publisher.loan_uninit() {
                Ok(s) => s.write_payload(self.template),
                Err(_) => return false,
            },
        };
        fill(sample.payload_mut());
        let ok = sample.send().is_ok();
        self.reload();
        ok
    }

    /// Sends `value` without waiting; false on failure.
    pub fn send(&mut self, value: T) -> bool {
        self.send_with(|m| *m = value)
    }

    /// Changes the template of the samples loaned from now on (the one already loaned keeps
    /// the old one).
    pub fn set_template(&mut self, template: T) {
        self.template = template;
    }

    /// The publisher.
    #[must_use]
    pub fn publisher(&self) -> &Publisher<S, T, ()> {
        &self.publisher
    }
}

impl<S: iceoryx2::service::Service, T: std::fmt::Debug + ZeroCopySend + Copy + Default + 'static>
    Preloaned<S, T>
{
    /// Wraps `publisher`; every loaned sample starts as `T::default()`.
    #[must_use]
    pub fn new(publisher: Publisher<S, T, ()>) -> Self {
        Self::with_template(publisher, T::default())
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
            joint: Preloaned::new(publisher(node, names, topics::JOINT_STATE)?),
            tool: Preloaned::new(publisher(node, names, topics::TOOL_POSE)?),
            status: Preloaned::new(publisher(node, names, topics::CONTROL_STATUS)?),
            wakes: [
                notifier(node, names, topics::JOINT_STATE.path())?,
                notifier(node, names, topics::TOOL_POSE.path())?,
                notifier(node, names, topics::CONTROL_STATUS.path())?,
            ],
            unnotified: false,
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
        let ok = self.status.send(self.last);
        self.unnotified = true;
        self.notify();
        ok
    }

    /// Wakes the readers of the three topics if anything was published since the last call
    /// (once per batch of statuses, not per sample).
    pub fn notify(&mut self) {
        if std::mem::take(&mut self.unnotified) {
            for w in &self.wakes {
                let _ = w.notify();
            }
        }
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
        self.unnotified = true;
        if !ok {
            self.send_errors += 1;
        }
        ok
    }
}

/// The control thread's status sink: hands each status to the [`StatusRelay`] thread, and wakes
/// it when it has a [`RelayWake`].
///
/// # Real-time
/// `publish` is a `try_send` on a bounded array channel whose receiver never blocks in
/// crossbeam (it sleeps on the iceoryx2 listener instead), so no crossbeam waker is ever
/// taken: no allocation, no lock. The wake-up ([`RelayWake::notify`]) never blocks and
/// allocates nothing; it makes a non-blocking system call only when the io thread has taken
/// the previous one, and only for the first status of a batch. A full channel drops the status
/// (the runner counts it).
pub struct RelayedStatus {
    tx: Sender<RunnerStatus>,
    wake: Option<RelayWake>,
}

impl RelayedStatus {
    /// Wakes the relay thread through `wake` after every status.
    #[must_use]
    pub fn with_wake(mut self, wake: RelayWake) -> Self {
        self.wake = Some(wake);
        self
    }
}

impl StatusSink for RelayedStatus {
    fn publish(&mut self, status: &RunnerStatus) -> bool {
        let ok = !matches!(self.tx.try_send(*status), Err(TrySendError::Full(_)));
        // Only the first status of a batch wakes the relay: with more queued, the relay is
        // awake and draining (it takes until the channel is empty, so it takes this one too)
        // or a notification is already pending.
        if let Some(w) = &self.wake
            && self.tx.len() <= 1
        {
            w.notify();
        }
        ok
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
    (RelayedStatus { tx, wake: None }, StatusRelay { rx, out })
}

impl StatusRelay {
    /// Publishes everything pending; returns false once the control thread's sink is gone and
    /// the channel is empty.
    pub fn drain(&mut self) -> bool {
        self.drain_with(|_| {})
    }

    /// As [`StatusRelay::drain`], showing each status to `seen` after publishing it; wakes the
    /// readers once at the end when anything was published.
    pub fn drain_with(&mut self, mut seen: impl FnMut(&RunnerStatus)) -> bool {
        let alive = loop {
            match self.rx.try_recv() {
                Ok(s) => {
                    let _ = self.out.publish(&s);
                    seen(&s);
                }
                Err(TryRecvError::Empty) => break true,
                Err(TryRecvError::Disconnected) => break false,
            }
        };
        self.out.notify();
        alive
    }

    /// Publishes the last status again, without its event ([`IpcStatus::heartbeat`]), and wakes
    /// the readers.
    pub fn heartbeat(&mut self) -> bool {
        let ok = self.out.heartbeat();
        self.out.notify();
        ok
    }

    /// Publishes `status` directly (for the state before the loop starts) and wakes the readers.
    pub fn publish_now(&mut self, status: &RunnerStatus) -> bool {
        let ok = self.out.publish(status);
        self.out.notify();
        ok
    }

    /// The publisher, for the final status.
    #[must_use]
    pub fn into_publisher(self) -> IpcStatus {
        self.out
    }
}
