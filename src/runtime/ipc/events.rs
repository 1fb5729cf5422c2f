//! Waking a node when a message is there, instead of polling.
//!
//! Beside every publish-subscribe service of a stack there is an iceoryx2 event service of the
//! same name ([`open_event`]). A publisher that should wake its readers is an [`Outlet`]: it
//! sends, then notifies. A reader that sleeps is an [`Inlet`]: a subscriber and a listener on
//! the same name. The reader's loop is always: drain the subscriber, act, then
//! [`Inlet::wait`] with a timeout. A notification is sticky until the listener takes it, so a
//! message sent between the drain and the wait still wakes the wait; a notification for a
//! message already drained only costs one empty drain. The timeout keeps shutdown requests and
//! peer timeouts working when nothing arrives.
//!
//! The control thread notifies only the control node's own io thread ([`RelayWake`]), through
//! a notifier it alone uses: an atomic compare-and-swap on the listener's shared state, and a
//! non-blocking datagram `send` only when the io thread has taken the previous notification.
//! No allocation once connected (`tests/ipc_rt_alloc.rs`); it never waits.
//!
//! Event services (each beside the topic of the same name, `slp/<instance>/<path>`):
//! `joint_state`, `tool_pose`, `control/status`, `trajectory`, `trajectory/ack`,
//! `perception/request`, `perception/ack`, `objects`, `sim/scene`, `camera/frame`,
//! `trajectory/timing`; and `control/relay` (no topic: the control thread waking its io thread).

use std::fmt::Debug;
use std::time::Duration;

use iceoryx2::node::Node;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::ZeroCopySend;

use super::{IpcError, MAX_NODES, MAX_PUBLISHERS, MAX_SUBSCRIBERS, Names, Svc, Topic, send_now};

/// Path of the control node's internal wake-up event (the control thread to its io thread).
pub const CONTROL_RELAY_EVENT: &str = "control/relay";

/// Opens (or creates) the event service `slp/<instance>/<path>`.
///
/// # Errors
/// [`IpcError::Service`].
pub fn open_event_path(
    node: &Node<Svc>,
    names: &Names,
    path: &str,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<Svc>, IpcError> {
    let full = format!("slp/{}/{path}", names.instance());
    let name = iceoryx2::prelude::ServiceName::new(&full).map_err(|e| IpcError::Service {
        service: full.clone(),
        message: format!("{e:?}"),
    })?;
    node.service_builder(&name)
        .event()
        .max_notifiers(MAX_PUBLISHERS)
        .max_listeners(MAX_SUBSCRIBERS)
        .max_nodes(MAX_NODES)
        .open_or_create()
        .map_err(|e| IpcError::Service {
            service: format!("{full} (event)"),
            message: format!("{e:?}"),
        })
}

/// Opens (or creates) the event service beside `topic` (same name).
///
/// # Errors
/// [`IpcError::Service`].
pub fn open_event<T: ?Sized>(
    node: &Node<Svc>,
    names: &Names,
    topic: Topic<T>,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<Svc>, IpcError> {
    open_event_path(node, names, topic.path())
}

/// A notifier on the event service `path`.
///
/// # Errors
/// [`IpcError`].
pub fn notifier(node: &Node<Svc>, names: &Names, path: &str) -> Result<Notifier<Svc>, IpcError> {
    open_event_path(node, names, path)?
        .notifier_builder()
        .create()
        .map_err(|e| IpcError::Port {
            port: "notifier",
            service: format!("slp/{}/{path}", names.instance()),
            message: format!("{e:?}"),
        })
}

/// A listener on the event service `path`.
///
/// # Errors
/// [`IpcError`].
pub fn listener(node: &Node<Svc>, names: &Names, path: &str) -> Result<Listener<Svc>, IpcError> {
    open_event_path(node, names, path)?
        .listener_builder()
        .create()
        .map_err(|e| IpcError::Port {
            port: "listener",
            service: format!("slp/{}/{path}", names.instance()),
            message: format!("{e:?}"),
        })
}

/// Sleeps until `listener` has a notification or `timeout` has passed, and takes every pending
/// notification. True when one came. A failed wait (an interrupted system call) counts as a
/// wake-up: the caller drains and waits again.
pub fn wait_on(listener: &Listener<Svc>, timeout: Duration) -> bool {
    match listener.timed_wait(|_| {}, timeout) {
        Ok(n) => {
            // Take the rest, so the next wait sleeps.
            let more = listener.try_wait(|_| {}).unwrap_or(0);
            n + more > 0
        }
        Err(_) => true,
    }
}

/// Takes every pending notification of `listener` without waiting; true when there was one.
pub fn take_pending(listener: &Listener<Svc>) -> bool {
    listener.try_wait(|_| {}).is_ok_and(|n| n > 0)
}

/// A publisher that wakes its readers: every send is followed by a notification on the event
/// service beside the topic.
pub struct Outlet<T: Debug + ZeroCopySend + Copy + 'static> {
    publisher: Publisher<Svc, T, ()>,
    wake: Notifier<Svc>,
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Outlet<T> {
    /// The publisher on `topic` and the notifier beside it.
    ///
    /// # Errors
    /// [`IpcError`].
    pub fn create(node: &Node<Svc>, names: &Names, topic: Topic<T>) -> Result<Self, IpcError> {
        let (path, qos) = (topic.path(), topic.qos());
        let publisher = super::open_topic_path::<T>(node, names, path, qos)?
            .publisher_builder()
            .create()
            .map_err(|e| IpcError::Port {
                port: "publisher",
                service: format!("slp/{}/{path}", names.instance()),
                message: e.to_string(),
            })?;
        Ok(Self {
            publisher,
            wake: notifier(node, names, path)?,
        })
    }

    /// Sends `value` without waiting, then wakes the readers; false when the send failed. (A
    /// failed notification only delays a reader to its timeout.)
    pub fn send(&self, value: T) -> bool {
        let ok = send_now(&self.publisher, value);
        if ok {
            let _ = self.wake.notify();
        }
        ok
    }

    /// The publisher (for its service's counts).
    #[must_use]
    pub fn publisher(&self) -> &Publisher<Svc, T, ()> {
        &self.publisher
    }
}

/// A subscriber that can sleep until its topic's publishers notify. Dereferences to the
/// subscriber, so `receive` works as on a plain one.
pub struct Inlet<T: Debug + ZeroCopySend + 'static> {
    subscriber: Subscriber<Svc, T, ()>,
    listener: Listener<Svc>,
}

impl<T: Debug + ZeroCopySend + 'static> Inlet<T> {
    /// The subscriber on `topic` (buffer: the topic's [`super::Qos`] unless `buffer` says) and
    /// the listener beside it.
    ///
    /// # Errors
    /// [`IpcError`].
    pub fn create(
        node: &Node<Svc>,
        names: &Names,
        topic: Topic<T>,
        buffer: Option<usize>,
    ) -> Result<Self, IpcError> {
        let qos = topic.qos();
        Self::build(node, names, topic.path(), qos, buffer.unwrap_or(qos.buffer))
    }

    fn build(
        node: &Node<Svc>,
        names: &Names,
        path: &str,
        qos: super::Qos,
        buffer: usize,
    ) -> Result<Self, IpcError> {
        let subscriber = super::open_topic_path::<T>(node, names, path, qos)?
            .subscriber_builder()
            .buffer_size(buffer)
            .create()
            .map_err(|e| IpcError::Port {
                port: "subscriber",
                service: format!("slp/{}/{path}", names.instance()),
                message: e.to_string(),
            })?;
        Ok(Self {
            subscriber,
            listener: listener(node, names, path)?,
        })
    }

    /// Sleeps until a publisher notifies or `timeout` passes ([`wait_on`]).
    pub fn wait(&self, timeout: Duration) -> bool {
        wait_on(&self.listener, timeout)
    }

    /// The listener (to attach to a WaitSet).
    #[must_use]
    pub fn listener(&self) -> &Listener<Svc> {
        &self.listener
    }
}

impl<T: Debug + ZeroCopySend + 'static> std::ops::Deref for Inlet<T> {
    type Target = Subscriber<Svc, T, ()>;

    fn deref(&self) -> &Self::Target {
        &self.subscriber
    }
}

/// The control thread's wake-up of its io thread: a notifier on [`CONTROL_RELAY_EVENT`].
///
/// # Real-time
/// [`RelayWake::notify`] never blocks and allocates nothing once connected: the uncontended
/// port mutex, an atomic compare-and-swap on the listener's state and, only when the io thread
/// has taken the previous notification, one non-blocking datagram `send`.
pub struct RelayWake {
    notifier: Notifier<Svc>,
}

impl RelayWake {
    /// The notifier of the control node of `names`.
    ///
    /// # Errors
    /// [`IpcError`].
    pub fn new(node: &Node<Svc>, names: &Names) -> Result<Self, IpcError> {
        Ok(Self {
            notifier: notifier(node, names, CONTROL_RELAY_EVENT)?,
        })
    }

    /// Wakes the io thread (errors ignored: the io thread's timeout is the fallback).
    pub fn notify(&self) {
        let _ = self.notifier.notify();
    }
}
