//! The recorder's subscriptions, one per topic of a run: each drains its queue into the
//! [`Sink`] (the payload's recorded bytes, its counter checked for gaps) and counts what it saw.

use std::fmt::Debug;

use iceoryx2::node::Node;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::ZeroCopySend;

use super::wire::Wire;
use super::{RECORD_BUFFER, RUN_TOPICS, RecordError, now_ns};
use crate::runtime::ipc::messages::TrajectoryAckMsg;
use crate::runtime::ipc::messages::{
    ControlCommandMsg, ControlStatusMsg, FrameHeaderMsg, JointStateMsg, ObjectListMsg,
    PerceptionAckMsg, PerceptionRequestMsg, SimSceneMsg, ToolPoseMsg, TrajectoryMsg,
};
use crate::runtime::ipc::{IpcError, Names, Svc, Topic, TopicKind};

/// Samples the recorder's scene subscriber holds (a scene is larger: 560 bytes).
const RECORD_BUFFER_SCENE: usize = 4096;
/// Samples each of its other subscribers holds.
const RECORD_BUFFER_LOW: usize = 64;
/// The counter a topic's messages carry (consecutive values; repeats allowed), if any.
type KeyFn<T> = fn(&T) -> Option<u64>;
/// The message's own stamp, if it has one.
type StampFn<T> = fn(&T) -> Option<u64>;

/// Counts gaps in a counter that should step by one (repeats allowed: heartbeats).
#[derive(Debug, Default, Clone, Copy)]
pub(super) struct GapCheck {
    last: Option<u64>,
    pub(super) gaps: u64,
}

impl GapCheck {
    pub(super) fn see(&mut self, v: u64) {
        if let Some(l) = self.last
            && v > l + 1
        {
            self.gaps += v - l - 1;
        }
        if self.last.is_none_or(|l| v > l) {
            self.last = Some(v);
        }
    }
}

/// What a subscription has seen.
#[derive(Debug, Default)]
pub(super) struct Counters {
    /// The MCAP channel the messages go to.
    pub(super) channel: u16,
    /// Messages recorded.
    pub(super) messages: u64,
    /// Payload bytes recorded.
    pub(super) bytes: u64,
    /// Gaps in the topic's counter.
    pub(super) gaps: GapCheck,
    /// Receive errors.
    pub(super) receive_errors: u64,
}

/// One topic's subscription: drains its queue into the sink and keeps its counters.
pub(super) trait Tap: Send {
    fn topic(&self) -> TopicKind;
    fn type_name(&self) -> &'static str;
    /// Drains the queue into `w`; the number of messages.
    fn drain(&mut self, w: &mut Sink) -> Result<usize, RecordError>;
    fn counters(&self) -> &Counters;
    fn counters_mut(&mut self) -> &mut Counters;
}

/// A message on its way to the writer thread.
pub(super) struct Pending {
    pub(super) header: mcap::records::MessageHeader,
    pub(super) data: Vec<u8>,
}

/// The receiving thread's end: messages go to the writer thread, so compressing and writing
/// never delay the draining of the queues.
pub(super) struct Sink {
    pub(super) tx: crossbeam_channel::Sender<Pending>,
    pub(super) buf: Vec<u8>,
}

impl Sink {
    fn write(
        &mut self,
        c: &mut Counters,
        publish_time: Option<u64>,
        data_len: usize,
    ) -> Result<(), RecordError> {
        let log_time = now_ns();
        c.messages += 1;
        c.bytes += data_len as u64;
        let header = mcap::records::MessageHeader {
            channel_id: c.channel,
            sequence: u32::try_from(c.messages).unwrap_or(u32::MAX),
            log_time,
            publish_time: publish_time.unwrap_or(log_time),
        };
        self.tx
            .send(Pending {
                header,
                data: self.buf.clone(),
            })
            .map_err(|_| RecordError::Thread {
                message: "the writer thread stopped".into(),
            })
    }
}

/// The subscription to a topic of fixed-size payloads.
struct TypedTap<T: Debug + ZeroCopySend + Wire + Copy + 'static> {
    topic: TopicKind,
    sub: Subscriber<Svc, T, ()>,
    key: KeyFn<T>,
    stamp: StampFn<T>,
    c: Counters,
}

impl<T: Debug + ZeroCopySend + Wire + Copy + 'static> Tap for TypedTap<T> {
    fn topic(&self) -> TopicKind {
        self.topic
    }
    fn type_name(&self) -> &'static str {
        T::TYPE
    }
    fn drain(&mut self, w: &mut Sink) -> Result<usize, RecordError> {
        let mut n = 0;
        loop {
            match self.sub.receive() {
                Ok(Some(s)) => {
                    let m = *s.payload();
                    drop(s);
                    w.buf.clear();
                    m.put(&mut w.buf);
                    if let Some(k) = (self.key)(&m) {
                        self.c.gaps.see(k);
                    }
                    let len = w.buf.len();
                    w.write(&mut self.c, (self.stamp)(&m), len)?;
                    n += 1;
                }
                Ok(None) => return Ok(n),
                Err(_) => {
                    self.c.receive_errors += 1;
                    return Ok(n);
                }
            }
        }
    }
    fn counters(&self) -> &Counters {
        &self.c
    }
    fn counters_mut(&mut self) -> &mut Counters {
        &mut self.c
    }
}

/// The subscription to the camera frames (a header and a slice of pixels).
struct FrameTap {
    sub: Subscriber<Svc, [u8], FrameHeaderMsg>,
    c: Counters,
}

impl Tap for FrameTap {
    fn topic(&self) -> TopicKind {
        TopicKind::CameraFrame
    }
    fn type_name(&self) -> &'static str {
        FrameHeaderMsg::TYPE
    }
    fn drain(&mut self, w: &mut Sink) -> Result<usize, RecordError> {
        let mut n = 0;
        loop {
            match self.sub.receive() {
                Ok(Some(s)) => {
                    let h = *s.user_header();
                    w.buf.clear();
                    h.put(&mut w.buf);
                    w.buf.extend_from_slice(s.payload());
                    drop(s);
                    self.c.gaps.see(h.seq);
                    let len = w.buf.len();
                    w.write(&mut self.c, Some(h.stamp_ns), len)?;
                    n += 1;
                }
                Ok(None) => return Ok(n),
                Err(_) => {
                    self.c.receive_errors += 1;
                    return Ok(n);
                }
            }
        }
    }
    fn counters(&self) -> &Counters {
        &self.c
    }
    fn counters_mut(&mut self) -> &mut Counters {
        &mut self.c
    }
}

/// The recorder's queue length on `topic`.
#[must_use]
pub fn record_buffer(topic: TopicKind) -> usize {
    match topic {
        TopicKind::JointState | TopicKind::ToolPose | TopicKind::ControlStatus => {
            RECORD_BUFFER.max(topic.qos().buffer)
        }
        TopicKind::SimScene => RECORD_BUFFER_SCENE.max(topic.qos().buffer),
        // Frames are large and come one per perception request: the usual queue.
        TopicKind::CameraFrame => topic.qos().buffer,
        _ => RECORD_BUFFER_LOW.max(topic.qos().buffer),
    }
}

/// Opens (or creates) `topic` as [`crate::runtime::ipc::open_topic`] does, with room for `buffer`
/// samples per subscriber.
///
/// # Errors
/// [`IpcError::Service`].
pub fn open_topic_with_buffer<T: Debug + ZeroCopySend + 'static>(
    node: &Node<Svc>,
    names: &Names,
    topic: Topic<T>,
    buffer: usize,
) -> Result<crate::runtime::ipc::Service<T>, IpcError> {
    let qos = topic.qos();
    node.service_builder(&names.service(topic)?)
        .publish_subscribe::<T>()
        .history_size(qos.history)
        .subscriber_max_buffer_size(buffer.max(qos.buffer))
        .enable_safe_overflow(true)
        .max_publishers(4)
        .max_subscribers(16)
        .max_nodes(32)
        .open_or_create()
        .map_err(|e| IpcError::Service {
            service: names.path(topic),
            message: format!("{e:?}"),
        })
}

/// Opens the camera-frame service as the perception node does (slice payload, frame header).
///
/// # Errors
/// [`IpcError::Service`].
pub fn open_frames(
    node: &Node<Svc>,
    names: &Names,
) -> Result<
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<Svc, [u8], FrameHeaderMsg>,
    IpcError,
> {
    let topic = TopicKind::CameraFrame;
    let qos = topic.qos();
    node.service_builder(&names.service(topic)?)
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

/// A [`TypedTap`] on `topic`, with the recorder's queue length.
fn typed<T: Debug + ZeroCopySend + Wire + Copy + 'static>(
    node: &Node<Svc>,
    names: &Names,
    topic: TopicKind,
    key: KeyFn<T>,
    stamp: StampFn<T>,
) -> Result<Box<dyn Tap>, IpcError> {
    let buffer = record_buffer(topic);
    let sub = open_topic_with_buffer(node, names, Topic::<T>::of(topic), buffer)?
        .subscriber_builder()
        .buffer_size(buffer)
        .create()
        .map_err(|e| IpcError::Port {
            port: "subscriber",
            service: names.path(topic),
            message: e.to_string(),
        })?;
    Ok(Box::new(TypedTap {
        topic,
        sub,
        key,
        stamp,
        c: Counters::default(),
    }))
}

/// A stamp that is 0 when absent.
fn nonzero(v: u64) -> Option<u64> {
    (v != 0).then_some(v)
}

/// A subscription to every topic of [`RUN_TOPICS`], in that order.
pub(super) fn taps(node: &Node<Svc>, names: &Names) -> Result<Vec<Box<dyn Tap>>, IpcError> {
    let mut out = Vec::with_capacity(RUN_TOPICS.len());
    for topic in RUN_TOPICS {
        let tap = match topic {
            TopicKind::Trajectory => {
                typed::<TrajectoryMsg>(node, names, topic, |m| Some(m.seq), |_| None)?
            }
            TopicKind::PerceptionRequest => typed::<PerceptionRequestMsg>(
                node,
                names,
                topic,
                |m| Some(m.seq),
                |m| nonzero(m.stamp_ns),
            )?,
            TopicKind::ControlCommand => {
                typed::<ControlCommandMsg>(node, names, topic, |_| None, |_| None)?
            }
            TopicKind::TrajectoryAck => {
                typed::<TrajectoryAckMsg>(node, names, topic, |_| None, |_| None)?
            }
            TopicKind::JointState => {
                typed::<JointStateMsg>(node, names, topic, |m| Some(m.tick), |m| Some(m.stamp_ns))?
            }
            TopicKind::ToolPose => {
                typed::<ToolPoseMsg>(node, names, topic, |_| None, |m| Some(m.stamp_ns))?
            }
            TopicKind::ControlStatus => typed::<ControlStatusMsg>(
                node,
                names,
                topic,
                |m| Some(m.tick),
                |m| Some(m.stamp_ns),
            )?,
            TopicKind::SimScene => {
                typed::<SimSceneMsg>(node, names, topic, |_| None, |m| Some(m.stamp_ns))?
            }
            TopicKind::Objects => {
                typed::<ObjectListMsg>(node, names, topic, |_| None, |m| nonzero(m.stamp_ns))?
            }
            TopicKind::PerceptionAck => {
                typed::<PerceptionAckMsg>(node, names, topic, |m| Some(m.seq), |_| None)?
            }
            TopicKind::CameraFrame => {
                let sub = open_frames(node, names)?
                    .subscriber_builder()
                    .buffer_size(record_buffer(topic))
                    .create()
                    .map_err(|e| IpcError::Port {
                        port: "subscriber",
                        service: names.path(topic),
                        message: e.to_string(),
                    })?;
                Box::new(FrameTap {
                    sub,
                    c: Counters::default(),
                })
            }
            // Not part of a run.
            TopicKind::BenchPing | TopicKind::BenchPong => continue,
        };
        out.push(tap);
    }
    Ok(out)
}

/// Sets the MCAP channel `tap`'s messages go to.
pub(super) fn set_channel(tap: &mut dyn Tap, ch: u16) {
    tap.counters_mut().channel = ch;
}
