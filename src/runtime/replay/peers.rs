//! The replayer's ports: it stands in for the peers of the node under test on a fresh
//! instance, publishing what they recorded and subscribing to what the node publishes.

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::{PortFactory as _, ZeroCopySend};

use super::ReplayError;
use crate::runtime::ipc::send_now;
use crate::runtime::ipc::{Names, Svc, Topic, open_topic};

/// A fresh instance for one part's replay, `replay-<pid>-<k>-<part>`.
pub(super) fn fresh_names(part: &str) -> Result<Names, ReplayError> {
    static K: AtomicU64 = AtomicU64::new(0);
    let k = K.fetch_add(1, Ordering::Relaxed);
    Ok(Names::new(&format!(
        "replay-{}-{k}-{part}",
        std::process::id()
    ))?)
}

/// A replayed peer's output: a publisher, the notifier that wakes the node, and the service
/// (to see when the node has subscribed).
pub(super) struct Out<T: std::fmt::Debug + ZeroCopySend + Copy + 'static> {
    publisher: Publisher<Svc, T, ()>,
    wake: Notifier<Svc>,
    topic: String,
    service: crate::runtime::ipc::Service<T>,
}

impl<T: std::fmt::Debug + ZeroCopySend + Copy + 'static> Out<T> {
    /// Opens `topic` with room for `buffer` samples per subscriber (at least its usual queue).
    pub(super) fn new(
        node: &iceoryx2::node::Node<Svc>,
        names: &Names,
        topic: Topic<T>,
        buffer: usize,
    ) -> Result<Self, ReplayError> {
        let service = crate::runtime::record::open_topic_with_buffer(node, names, topic, buffer)?;
        let publisher = service
            .publisher_builder()
            .create()
            .map_err(|e| ReplayError::Failed {
                message: format!("publisher on {}: {e}", names.path(topic)),
            })?;
        let wake = crate::runtime::ipc::open_event(node, names, topic)?
            .notifier_builder()
            .create()
            .map_err(|e| ReplayError::Failed {
                message: format!("notifier on {}: {e}", names.path(topic)),
            })?;
        Ok(Self {
            publisher,
            wake,
            topic: names.path(topic),
            service,
        })
    }

    /// Publishes `v` and wakes the node.
    pub(super) fn send(&self, v: T) -> Result<(), ReplayError> {
        if !send_now(&self.publisher, v) {
            return Err(ReplayError::Failed {
                message: format!("cannot send on {}", self.topic),
            });
        }
        let _ = self.wake.notify();
        Ok(())
    }

    /// Whether the node under test has subscribed.
    pub(super) fn subscribed(&self) -> bool {
        self.service.dynamic_config().number_of_subscribers() > 0
    }
}

/// A subscriber to what the node under test publishes on `topic`, with its usual queue.
pub(super) fn subscriber<T: std::fmt::Debug + ZeroCopySend + Copy + 'static>(
    node: &iceoryx2::node::Node<Svc>,
    names: &Names,
    topic: Topic<T>,
) -> Result<Subscriber<Svc, T, ()>, ReplayError> {
    open_topic(node, names, topic)?
        .subscriber_builder()
        .buffer_size(topic.qos().buffer)
        .create()
        .map_err(|e| ReplayError::Failed {
            message: format!("subscriber on {}: {e}", names.path(topic)),
        })
}

/// Waits (polling every 1 ms) until `ready`, or fails naming `what` after `timeout`.
pub(super) fn wait_for(
    timeout: Duration,
    what: &str,
    mut ready: impl FnMut() -> bool,
) -> Result<(), ReplayError> {
    let start = Instant::now();
    while !ready() {
        if start.elapsed() > timeout {
            return Err(ReplayError::Failed {
                message: format!("waited {:.0} s for {what}", timeout.as_secs_f64()),
            });
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    Ok(())
}
