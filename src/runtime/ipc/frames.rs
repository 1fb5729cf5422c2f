//! Camera frames over iceoryx2: a [`FrameHeaderMsg`] user header and the pixels as the sample's
//! `[u8]` slice, with the event service of the same name beside the topic (see
//! [`super::events`]). [`FrameOutlet`] publishes and wakes the readers; [`FrameInlet`] receives
//! the newest frame and sleeps on the listener between frames.
//!
//! Two topics carry frames: `camera/frame` (every frame the perception node captured, for
//! pictures) and `lab/camera` (the simulated lab's camera, from `slp sim serve` to the
//! mission's perception node).

use std::time::Duration;

use iceoryx2::node::Node;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::AllocationStrategy;
use slp_hal::GrayFrame;

use super::events::{listener, notifier, wait_on};
use super::messages::{FrameError, FrameHeaderMsg};
use super::{IpcError, Names, Svc, Topic};

/// The slice length a frame publisher starts with (640 x 480); larger frames grow it.
const INITIAL_SLICE_LEN: usize = 640 * 480;

/// A frame publisher and the notifier beside it.
pub struct FrameOutlet {
    publisher: Publisher<Svc, [u8], FrameHeaderMsg>,
    wake: Notifier<Svc>,
    path: String,
}

impl std::fmt::Debug for FrameOutlet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FrameOutlet")
            .field("path", &self.path)
            .finish_non_exhaustive()
    }
}

/// The `slp/<instance>/<topic>` service of frames, opened or created with the topic's QoS.
fn frame_service(
    node: &Node<Svc>,
    names: &Names,
    topic: Topic<[u8]>,
) -> Result<
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<Svc, [u8], FrameHeaderMsg>,
    IpcError,
> {
    let qos = topic.qos();
    let service = names.service(topic)?;
    node.service_builder(&service)
        .publish_subscribe::<[u8]>()
        .user_header::<FrameHeaderMsg>()
        .history_size(qos.history)
        .subscriber_max_buffer_size(qos.buffer)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| IpcError::Service {
            service: names.path(topic),
            message: format!("{e:?}"),
        })
}

impl FrameOutlet {
    /// The publisher of frames on `topic` and its notifier.
    ///
    /// # Errors
    /// [`IpcError`] when the service or a port cannot be had.
    pub fn create(node: &Node<Svc>, names: &Names, topic: Topic<[u8]>) -> Result<Self, IpcError> {
        let path = names.path(topic);
        let publisher = frame_service(node, names, topic)?
            .publisher_builder()
            .initial_max_slice_len(INITIAL_SLICE_LEN)
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .create()
            .map_err(|e| IpcError::Port {
                port: "publisher",
                service: path.clone(),
                message: format!("{e:?}"),
            })?;
        let wake = notifier(node, names, topic.path())?;
        Ok(Self {
            publisher,
            wake,
            path,
        })
    }

    /// Publishes `frame` as frame number `seq`, then wakes the readers.
    ///
    /// # Errors
    /// iceoryx2's message when no sample can be loaned or sent.
    pub fn send(&self, frame: &GrayFrame, seq: u64) -> Result<(), String> {
        let header = FrameHeaderMsg::of(frame, seq);
        let mut sample = self
            .publisher
            .loan_slice_uninit(frame.pixels.len())
            .map_err(|e| format!("{}: {e:?}", self.path))?;
        *sample.user_header_mut() = header;
        sample
            .write_from_slice(&frame.pixels)
            .send()
            .map_err(|e| format!("{}: {e:?}", self.path))?;
        let _ = self.wake.notify();
        Ok(())
    }
}

/// Why a [`FrameInlet`] gave no frame.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum FrameInletError {
    /// iceoryx2 failed to hand over a sample.
    #[error("{path}: receiving a frame: {message}")]
    Receive {
        /// The service.
        path: String,
        /// iceoryx2's message.
        message: String,
    },
    /// A sample's pixels do not match its header.
    #[error("{path}: frame {seq}: {error}")]
    Malformed {
        /// The service.
        path: String,
        /// The frame's number.
        seq: u64,
        /// What is wrong.
        error: FrameError,
    },
}

/// A subscriber to frames on a topic, and the listener beside it.
pub struct FrameInlet {
    subscriber: Subscriber<Svc, [u8], FrameHeaderMsg>,
    listener: Listener<Svc>,
    path: String,
}

impl std::fmt::Debug for FrameInlet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FrameInlet")
            .field("path", &self.path)
            .finish_non_exhaustive()
    }
}

impl FrameInlet {
    /// The subscriber to `topic` (its QoS buffer) and its listener.
    ///
    /// # Errors
    /// [`IpcError`] when the service or a port cannot be had.
    pub fn create(node: &Node<Svc>, names: &Names, topic: Topic<[u8]>) -> Result<Self, IpcError> {
        let path = names.path(topic);
        let subscriber = frame_service(node, names, topic)?
            .subscriber_builder()
            .buffer_size(topic.qos().buffer)
            .create()
            .map_err(|e| IpcError::Port {
                port: "subscriber",
                service: path.clone(),
                message: format!("{e:?}"),
            })?;
        let listener = listener(node, names, topic.path())?;
        Ok(Self {
            subscriber,
            listener,
            path,
        })
    }

    /// Takes every frame waiting and copies the newest into `frame` (its buffer reused); its
    /// header, or `None` when nothing was waiting (`frame` untouched).
    ///
    /// # Errors
    /// [`FrameInletError`]: a failed receive, or a sample whose pixels do not match its header
    /// (`frame`'s content is then unspecified).
    pub fn receive_newest(
        &self,
        frame: &mut GrayFrame,
    ) -> Result<Option<FrameHeaderMsg>, FrameInletError> {
        let mut newest = None;
        loop {
            match self.subscriber.receive() {
                Ok(Some(sample)) => {
                    let header = *sample.user_header();
                    header.to_frame(sample.payload(), frame).map_err(|error| {
                        FrameInletError::Malformed {
                            path: self.path.clone(),
                            seq: header.seq,
                            error,
                        }
                    })?;
                    newest = Some(header);
                }
                Ok(None) => return Ok(newest),
                Err(e) => {
                    return Err(FrameInletError::Receive {
                        path: self.path.clone(),
                        message: format!("{e:?}"),
                    });
                }
            }
        }
    }

    /// Sleeps until a publisher notifies or `timeout` passes.
    pub fn wait(&self, timeout: Duration) -> bool {
        wait_on(&self.listener, timeout)
    }

    /// The service, `slp/<instance>/<topic>`.
    #[must_use]
    pub fn path(&self) -> &str {
        &self.path
    }
}
