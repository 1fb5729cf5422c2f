//! `slp run --record FILE.mcap`: every iceoryx2 message of the run's instance, with its receive
//! time, in an MCAP file (the robotics log format Foxglove and the `mcap` tools read).
//!
//! # What the file holds
//! - One channel per publish-subscribe service of the stack, topic = the service name
//!   (`slp/<instance>/joint_state`, ...), schema = the Rust payload type (`slp::JointStateMsg`, its
//!   layout as text, schema encoding [`SCHEMA_ENCODING`]), message encoding [`MESSAGE_ENCODING`]:
//!   the `#[repr(C)]` payload's memory image (little-endian, no padding; see [`wire`]). Camera
//!   frames are the 24-byte [`FrameHeaderMsg`] user header followed by the grey pixels.
//! - Beside the raw channel, the low-rate topics (trajectories, their acknowledgements,
//!   perception requests, answers and object lists, control commands) have a JSON channel
//!   `<service>.json` (message encoding `json`, fields by name), which Foxglove shows and plots
//!   as it is; the replay reads the raw channels only.
//! - `log_time`: when the recorder received the message, ns since the Unix epoch.
//!   `publish_time`: the message's own stamp where it has one (the arm's clock, ns: joint
//!   states, tool poses, statuses, object lists, scenes, frames), else the receive time.
//!   `sequence`: the message's number on its channel, from 1.
//! - The channel [`RUN_TOPIC`] (JSON): first the run's description ([`RunMeta`]: scenario,
//!   seed, timeouts), last the recorder's own summary ([`RecordSummary`]: counts and losses).
//!
//! # Losing nothing
//! The recorder is one more iceoryx2 participant (two threads of `slp run`) that subscribes to
//! every service before any node starts, so it sees every message from the first. iceoryx2
//! never lets a slow subscriber hold a publisher back: the services overflow safely (a full
//! subscriber queue drops its oldest sample), so the recorder cannot block or change the stack,
//! but it could lose messages if it fell behind. So one thread only drains the queues (a copy
//! per message) and hands the messages to a second that compresses and writes; and the queues
//! are large: the recorder creates the high-rate services (joint states, tool poses, statuses;
//! scenes with half as many) with room for [`RECORD_BUFFER`] samples per subscriber. The nodes
//! open them with their usual, smaller requirement, which a larger service satisfies; a
//! subscriber that asks for no size gets the larger queue, which changes nothing for one that
//! drains it (a recorded run's report is the same as an unrecorded one's). Loss is detected,
//! not assumed away: every topic with a counter (control ticks, trajectory and request numbers,
//! frame numbers) is checked for gaps, and the tool-pose count against the joint-state count;
//! the summary reports them and `slp run` says so.
//!
//! Not recorded: the event services beside the topics (wake-ups that carry no data).
//!
//! [`FrameHeaderMsg`]: crate::ipc::messages::FrameHeaderMsg

pub mod wire;

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use iceoryx2::node::Node;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};
use slp_sim::scenario::Scenario;

use crate::ipc::messages::{
    ControlCommandMsg, ControlStatusMsg, FrameHeaderMsg, JointStateMsg, ObjectListMsg,
    PerceptionAckMsg, PerceptionRequestMsg, SimSceneMsg, ToolPoseMsg, TrajectoryMsg,
};
use crate::ipc::ports::TrajectoryAckMsg;
use crate::ipc::{IpcError, Names, Svc, TopicKind, create_node};
use wire::Wire;

/// Schema encoding of the payload channels: a text description of the `#[repr(C)]` layout.
pub const SCHEMA_ENCODING: &str = "x-slp-repr-c";
/// Message encoding of the payload channels: the payload's little-endian memory image.
pub const MESSAGE_ENCODING: &str = "x-slp-repr-c-le";
/// The channel of the run's description and the recorder's summary (JSON).
pub const RUN_TOPIC: &str = "slp/recording";
/// Suffix of the JSON twin of a low-rate topic's channel (`slp/<instance>/trajectory.json`).
pub const JSON_SUFFIX: &str = ".json";
/// Version of this file layout, in [`RunMeta::format`].
pub const FORMAT: u32 = 1;
/// Samples each of the recorder's high-rate subscribers holds.
pub const RECORD_BUFFER: usize = 8192;
/// Samples the recorder's scene subscriber holds (a scene is larger: 560 bytes).
const RECORD_BUFFER_SCENE: usize = 4096;
/// Samples each of its other subscribers holds.
const RECORD_BUFFER_LOW: usize = 64;
/// How long the recorder sleeps when every queue is empty.
const IDLE: Duration = Duration::from_micros(200);

/// The topics of a run, in the order the recorder drains them each pass (requests before
/// their answers, so the log order follows cause and effect as closely as a poller can).
pub const RUN_TOPICS: [TopicKind; 11] = [
    TopicKind::Trajectory,
    TopicKind::PerceptionRequest,
    TopicKind::ControlCommand,
    TopicKind::TrajectoryAck,
    TopicKind::JointState,
    TopicKind::ToolPose,
    TopicKind::ControlStatus,
    TopicKind::SimScene,
    TopicKind::CameraFrame,
    TopicKind::Objects,
    TopicKind::PerceptionAck,
];

/// What can go wrong recording.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RecordError {
    /// The file cannot be created or written.
    #[error("recording to {path}: {message}")]
    File {
        /// The file.
        path: PathBuf,
        /// What failed.
        message: String,
    },
    /// The services cannot be opened.
    #[error("recorder: {0}")]
    Ipc(#[from] IpcError),
    /// The recorder thread failed.
    #[error("recorder thread: {message}")]
    Thread {
        /// What failed.
        message: String,
    },
}

/// Where and what to record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecordSpec {
    /// The MCAP file to write.
    pub path: PathBuf,
    /// The scenario's TOML text when it came from a file (a built-in is named instead).
    pub scenario_toml: Option<String>,
}

impl RecordSpec {
    /// Records to `path`; `scenario_arg` is what `slp run` was given (a built-in name or a
    /// file): a file's text goes into the recording so a replay needs nothing else.
    #[must_use]
    pub fn for_cli(path: &Path, scenario_arg: &str) -> Self {
        let p = Path::new(scenario_arg);
        Self {
            path: path.to_path_buf(),
            scenario_toml: p
                .is_file()
                .then(|| std::fs::read_to_string(p).ok())
                .flatten(),
        }
    }
}

/// The run's description, the first message on [`RUN_TOPIC`].
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunMeta {
    /// [`FORMAT`].
    pub format: u32,
    /// `slp`'s version.
    pub slp_version: String,
    /// The iceoryx2 instance recorded.
    pub instance: String,
    /// The scenario's name.
    pub scenario_name: String,
    /// The scenario as `slp` read it (JSON text), to check a replay's scenario against.
    pub scenario: String,
    /// The scenario file's text, when it came from a file.
    pub scenario_toml: Option<String>,
    /// The planner's RRT seed.
    pub seed: u64,
    /// The nodes' peer timeout, s.
    pub peer_timeout_s: f64,
    /// When recording started, ns since the Unix epoch.
    pub started_unix_ns: u64,
    /// The faults injected (`--fault` specs), replayed with the run.
    #[serde(default)]
    pub faults: Vec<String>,
}

/// One topic of the summary.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct TopicSummary {
    /// Service name.
    pub topic: String,
    /// Payload type.
    pub type_name: String,
    /// Messages recorded.
    pub messages: u64,
    /// Payload bytes recorded.
    pub bytes: u64,
    /// Numbers missing from the topic's counter (ticks, sequence numbers), if it has one.
    pub gaps: u64,
    /// Receive errors.
    pub receive_errors: u64,
}

/// What the recorder did, the last message on [`RUN_TOPIC`].
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct RecordSummary {
    /// The file.
    pub path: PathBuf,
    /// Messages recorded, all topics.
    pub messages: u64,
    /// Per topic.
    pub topics: Vec<TopicSummary>,
    /// Gaps found in the counters plus tool poses missing against joint states: 0 when nothing
    /// was lost that the recorder can tell.
    pub lost: u64,
    /// How long the recorder ran, s.
    pub wall_s: f64,
    /// Size of the file, bytes (filled in after it is closed; 0 inside the file).
    pub file_bytes: u64,
}

fn now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
}

/// The counter a topic's messages carry (consecutive values; repeats allowed), if any.
type KeyFn<T> = fn(&T) -> Option<u64>;
/// The message's own stamp, if it has one.
type StampFn<T> = fn(&T) -> Option<u64>;

/// Counts gaps in a counter that should step by one (repeats allowed: heartbeats).
#[derive(Debug, Default, Clone, Copy)]
struct GapCheck {
    last: Option<u64>,
    gaps: u64,
}

impl GapCheck {
    fn see(&mut self, v: u64) {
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

struct Counters {
    channel: u16,
    messages: u64,
    bytes: u64,
    gaps: GapCheck,
    receive_errors: u64,
}

trait Tap: Send {
    fn topic(&self) -> TopicKind;
    fn type_name(&self) -> &'static str;
    /// Drains the queue into `w`; the number of messages.
    fn drain(&mut self, w: &mut Sink) -> Result<usize, RecordError>;
    fn counters(&self) -> &Counters;
    fn counters_mut(&mut self) -> &mut Counters;
}

/// A message on its way to the writer thread.
struct Pending {
    header: mcap::records::MessageHeader,
    data: Vec<u8>,
}

/// The receiving thread's end: messages go to the writer thread, so compressing and writing
/// never delay the draining of the queues.
struct Sink {
    tx: crossbeam_channel::Sender<Pending>,
    buf: Vec<u8>,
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

struct TypedTap<T: Debug + ZeroCopySend + Wire + Copy + 'static> {
    topic: TopicKind,
    sub: Subscriber<Svc, T, ()>,
    key: KeyFn<T>,
    stamp: StampFn<T>,
    c: Counters,
}

use std::fmt::Debug;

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

/// Opens (or creates) `topic` as [`crate::ipc::open_topic`] does, with room for `buffer`
/// samples per subscriber.
///
/// # Errors
/// [`IpcError::Service`].
pub fn open_topic_with_buffer<T: Debug + ZeroCopySend + 'static>(
    node: &Node<Svc>,
    names: &Names,
    topic: TopicKind,
    buffer: usize,
) -> Result<crate::ipc::Topic<T>, IpcError> {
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

fn typed<T: Debug + ZeroCopySend + Wire + Copy + 'static>(
    node: &Node<Svc>,
    names: &Names,
    topic: TopicKind,
    key: KeyFn<T>,
    stamp: StampFn<T>,
) -> Result<Box<dyn Tap>, IpcError> {
    let buffer = record_buffer(topic);
    let sub = open_topic_with_buffer::<T>(node, names, topic, buffer)?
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
        c: Counters {
            channel: 0,
            messages: 0,
            bytes: 0,
            gaps: GapCheck::default(),
            receive_errors: 0,
        },
    }))
}

fn nonzero(v: u64) -> Option<u64> {
    (v != 0).then_some(v)
}

fn taps(node: &Node<Svc>, names: &Names) -> Result<Vec<Box<dyn Tap>>, IpcError> {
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
                    c: Counters {
                        channel: 0,
                        messages: 0,
                        bytes: 0,
                        gaps: GapCheck::default(),
                        receive_errors: 0,
                    },
                })
            }
            // Not part of a run.
            TopicKind::BenchPing | TopicKind::BenchPong => continue,
        };
        out.push(tap);
    }
    Ok(out)
}

/// Encodes a payload's bytes as JSON.
type JsonFn = fn(&[u8]) -> Option<String>;

/// The JSON encoder of a topic that also gets a JSON channel (for Foxglove and other viewers):
/// the planner's and perception's decisions and answers, a few hundred messages a run. The
/// high-rate topics (joint states, tool poses, statuses, scenes: millions) and the frames have
/// their raw channel only.
fn json_twin(topic: TopicKind) -> Option<JsonFn> {
    use crate::ipc::messages as m;
    Some(match topic {
        TopicKind::Trajectory => wire::json_of::<m::TrajectoryMsg>,
        TopicKind::PerceptionRequest => wire::json_of::<m::PerceptionRequestMsg>,
        TopicKind::ControlCommand => wire::json_of::<m::ControlCommandMsg>,
        TopicKind::TrajectoryAck => wire::json_of::<TrajectoryAckMsg>,
        TopicKind::Objects => wire::json_of::<m::ObjectListMsg>,
        TopicKind::PerceptionAck => wire::json_of::<m::PerceptionAckMsg>,
        _ => return None,
    })
}

/// The schema text of a topic's payload.
#[must_use]
pub fn schema_of(topic: TopicKind) -> (&'static str, String) {
    use crate::ipc::messages as m;
    match topic {
        TopicKind::Trajectory => (
            m::TrajectoryMsg::TYPE,
            wire::schema_text::<m::TrajectoryMsg>("Only the first `len` waypoints count."),
        ),
        TopicKind::PerceptionRequest => (
            m::PerceptionRequestMsg::TYPE,
            wire::schema_text::<m::PerceptionRequestMsg>("kind: 1 observe, 2 marker, 3 calibrate."),
        ),
        TopicKind::ControlCommand => (
            m::ControlCommandMsg::TYPE,
            wire::schema_text::<m::ControlCommandMsg>("kind: 1 stop, 2 stop when idle."),
        ),
        TopicKind::TrajectoryAck => (
            TrajectoryAckMsg::TYPE,
            wire::schema_text::<TrajectoryAckMsg>("accepted: 1 yes, 0 refused."),
        ),
        TopicKind::JointState => (
            m::JointStateMsg::TYPE,
            wire::schema_text::<m::JointStateMsg>("Stamps: the arm's clock, ns."),
        ),
        TopicKind::ToolPose => (
            m::ToolPoseMsg::TYPE,
            wire::schema_text::<m::ToolPoseMsg>("rotation_ijkw: unit quaternion."),
        ),
        TopicKind::ControlStatus => (
            m::ControlStatusMsg::TYPE,
            wire::schema_text::<m::ControlStatusMsg>(
                "mode: 0 holding, 1 tracking, 2 stopped, 3 faulted; event: 0 none, 1 started, 2 done, 3 rejected, 4 fault, 5 settled.",
            ),
        ),
        TopicKind::SimScene => (
            m::SimSceneMsg::TYPE,
            wire::schema_text::<m::SimSceneMsg>(
                "boxes[i] = [x_m, y_m, theta_rad, base_z_m]; only the first `count`.",
            ),
        ),
        TopicKind::Objects => (
            m::ObjectListMsg::TYPE,
            wire::schema_text::<m::ObjectListMsg>(
                "Only the first `count` objects count; pose = [x_m, y_m, theta_rad].",
            ),
        ),
        TopicKind::PerceptionAck => (
            m::PerceptionAckMsg::TYPE,
            wire::schema_text::<m::PerceptionAckMsg>("ok: 1 succeeded, 0 failed (code)."),
        ),
        TopicKind::CameraFrame => (
            m::FrameHeaderMsg::TYPE,
            wire::schema_text::<m::FrameHeaderMsg>(
                "A message is this 24-byte header followed by width_px * height_px grey pixels (u8, row-major).",
            ),
        ),
        TopicKind::BenchPing | TopicKind::BenchPong => ("slp::BenchMsg", String::new()),
    }
}

fn file_err(path: &Path) -> impl Fn(mcap::McapError) -> RecordError + '_ {
    move |e| RecordError::File {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// A running recorder.
///
/// Dropping it without [`Recorder::finish`] (a run that failed to start) stops the thread too;
/// the file is then closed as far as it got.
pub struct Recorder {
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<Result<RecordSummary, RecordError>>>,
}

impl Drop for Recorder {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The run's description for `scenario` under `names`.
#[must_use]
pub fn run_meta(
    names: &Names,
    scenario: &Scenario,
    spec: &RecordSpec,
    seed: u64,
    peer_timeout: Duration,
    faults: &[crate::faults::FaultSpec],
) -> RunMeta {
    RunMeta {
        format: FORMAT,
        slp_version: env!("CARGO_PKG_VERSION").to_owned(),
        instance: names.instance().to_owned(),
        scenario_name: scenario.name.clone(),
        scenario: serde_json::to_string(scenario).unwrap_or_default(),
        scenario_toml: spec.scenario_toml.clone(),
        seed,
        peer_timeout_s: peer_timeout.as_secs_f64(),
        started_unix_ns: now_ns(),
        faults: faults.iter().map(ToString::to_string).collect(),
    }
}

/// Starts recording every service of `names` to `spec.path`: creates the file and subscribes
/// to every topic before returning, so a node started afterwards loses nothing to it.
///
/// # Errors
/// [`RecordError`] when the file or a subscriber cannot be created.
pub fn start(names: &Names, spec: &RecordSpec, meta: RunMeta) -> Result<Recorder, RecordError> {
    let path = spec.path.clone();
    let file = File::create(&path).map_err(|e| RecordError::File {
        path: path.clone(),
        message: e.to_string(),
    })?;
    let (ready_tx, ready_rx) = crossbeam_channel::bounded::<Result<(), RecordError>>(1);
    let stop = Arc::new(AtomicBool::new(false));
    let names = names.clone();
    let stop_t = stop.clone();
    let thread = std::thread::Builder::new()
        .name("slp-recorder".into())
        .spawn(move || {
            let setup = (|| -> Result<_, RecordError> {
                let node = create_node(&names, "recorder")?;
                let taps = taps(&node, &names)?;
                let writer = mcap::WriteOptions::new()
                    .compression(Some(mcap::Compression::Zstd))
                    .profile("")
                    .create(BufWriter::new(file))
                    .map_err(file_err(&path))?;
                Ok((node, taps, writer))
            })();
            let (node, mut taps, writer) = match setup {
                Ok(v) => {
                    let _ = ready_tx.send(Ok(()));
                    v
                }
                Err(e) => {
                    let _ = ready_tx.send(Err(e));
                    return Err(RecordError::Thread {
                        message: "setup failed".into(),
                    });
                }
            };
            record_loop(&node, &mut taps, writer, &path, &meta, &stop_t)
        })
        .map_err(|e| RecordError::Thread {
            message: e.to_string(),
        })?;
    match ready_rx.recv() {
        Ok(Ok(())) => Ok(Recorder {
            stop,
            thread: Some(thread),
        }),
        Ok(Err(e)) => {
            let _ = thread.join();
            Err(e)
        }
        Err(_) => Err(match thread.join() {
            Ok(Err(e)) => e,
            _ => RecordError::Thread {
                message: "the recorder thread ended during setup".into(),
            },
        }),
    }
}

fn record_loop(
    _node: &Node<Svc>,
    taps: &mut [Box<dyn Tap>],
    mut writer: mcap::Writer<BufWriter<File>>,
    path: &Path,
    meta: &RunMeta,
    stop: &AtomicBool,
) -> Result<RecordSummary, RecordError> {
    let started = Instant::now();
    let fe = file_err(path);
    let json_schema = writer
        .add_schema("slp.Recording", "jsonschema", br#"{"type":"object"}"#)
        .map_err(&fe)?;
    let run_channel = writer
        .add_channel(json_schema, RUN_TOPIC, "json", &BTreeMap::new())
        .map_err(&fe)?;
    let names = Names::new(&meta.instance)?;
    let mut twins: BTreeMap<u16, (u16, JsonFn)> = BTreeMap::new();
    for tap in taps.iter_mut() {
        let (type_name, text) = schema_of(tap.topic());
        let schema = writer
            .add_schema(type_name, SCHEMA_ENCODING, text.as_bytes())
            .map_err(&fe)?;
        let mut md = BTreeMap::new();
        md.insert("type".to_owned(), tap.type_name().to_owned());
        let ch = writer
            .add_channel(schema, &names.path(tap.topic()), MESSAGE_ENCODING, &md)
            .map_err(&fe)?;
        set_channel(tap.as_mut(), ch);
        if let Some(encode) = json_twin(tap.topic()) {
            let js = writer
                .add_schema(
                    &format!("{type_name}.json"),
                    "jsonschema",
                    format!(r#"{{"type":"object","title":"{type_name}"}}"#).as_bytes(),
                )
                .map_err(&fe)?;
            let twin = writer
                .add_channel(
                    js,
                    &format!("{}{JSON_SUFFIX}", names.path(tap.topic())),
                    "json",
                    &md,
                )
                .map_err(&fe)?;
            twins.insert(ch, (twin, encode));
        }
    }
    let json_header = |seq: u32| {
        let t = now_ns();
        mcap::records::MessageHeader {
            channel_id: run_channel,
            sequence: seq,
            log_time: t,
            publish_time: t,
        }
    };
    let meta_json = serde_json::to_vec(meta).map_err(|e| RecordError::Thread {
        message: e.to_string(),
    })?;
    writer
        .write_to_known_channel(&json_header(1), &meta_json)
        .map_err(&fe)?;
    // The writer thread: compresses and writes while this one keeps draining.
    let (tx, rx) = crossbeam_channel::unbounded::<Pending>();
    let wpath = path.to_path_buf();
    let writer_thread = std::thread::Builder::new()
        .name("slp-recorder-writer".into())
        .spawn(move || -> Result<(), RecordError> {
            let fe = file_err(&wpath);
            for p in rx {
                writer
                    .write_to_known_channel(&p.header, &p.data)
                    .map_err(&fe)?;
                if let Some((twin, encode)) = twins.get(&p.header.channel_id)
                    && let Some(text) = encode(&p.data)
                {
                    let mut h = p.header;
                    h.channel_id = *twin;
                    writer
                        .write_to_known_channel(&h, text.as_bytes())
                        .map_err(&fe)?;
                }
            }
            writer.finish().map_err(&fe)?;
            Ok(())
        })
        .map_err(|e| RecordError::Thread {
            message: e.to_string(),
        })?;
    let mut sink = Sink {
        tx,
        buf: Vec::with_capacity(1 << 20),
    };
    let drained = (|| -> Result<(), RecordError> {
        loop {
            // Read the flag before the pass: the last pass after a stop drains what is left.
            let stopping = stop.load(Ordering::Acquire);
            let mut n = 0;
            for tap in taps.iter_mut() {
                n += tap.drain(&mut sink)?;
            }
            if stopping && n == 0 {
                return Ok(());
            }
            if n == 0 {
                std::thread::sleep(IDLE);
            }
        }
    })();
    let finish = |sink: Sink| -> Result<(), RecordError> {
        drop(sink);
        writer_thread.join().map_err(|_| RecordError::Thread {
            message: "the writer thread panicked".into(),
        })?
    };
    if let Err(e) = drained {
        // The writer's own error says more than "it stopped".
        finish(sink)?;
        return Err(e);
    }
    let topics: Vec<TopicSummary> = taps
        .iter()
        .map(|t| {
            let c = t.counters();
            TopicSummary {
                topic: names.path(t.topic()),
                type_name: t.type_name().to_owned(),
                messages: c.messages,
                bytes: c.bytes,
                gaps: c.gaps.gaps,
                receive_errors: c.receive_errors,
            }
        })
        .collect();
    let count = |k: TopicKind| {
        taps.iter()
            .find(|t| t.topic() == k)
            .map_or(0, |t| t.counters().messages)
    };
    let pose_missing = count(TopicKind::JointState).abs_diff(count(TopicKind::ToolPose));
    let lost = topics
        .iter()
        .map(|t| t.gaps + t.receive_errors)
        .sum::<u64>()
        + pose_missing;
    let summary = RecordSummary {
        path: path.to_path_buf(),
        messages: topics.iter().map(|t| t.messages).sum(),
        topics,
        lost,
        wall_s: started.elapsed().as_secs_f64(),
        file_bytes: 0,
    };
    let json = serde_json::to_vec(&summary).map_err(|e| RecordError::Thread {
        message: e.to_string(),
    })?;
    let sent = sink.tx.send(Pending {
        header: json_header(2),
        data: json,
    });
    finish(sink)?;
    sent.map_err(|_| RecordError::Thread {
        message: "the writer thread stopped".into(),
    })?;
    Ok(summary)
}

fn set_channel(tap: &mut dyn Tap, ch: u16) {
    tap.counters_mut().channel = ch;
}

impl Recorder {
    /// Stops after draining what is queued, closes the file and returns the summary (with the
    /// file's size).
    ///
    /// # Errors
    /// [`RecordError`] when writing failed at any point.
    pub fn finish(mut self) -> Result<RecordSummary, RecordError> {
        self.stop.store(true, Ordering::Release);
        let thread = self.thread.take().ok_or_else(|| RecordError::Thread {
            message: "the recorder was already finished".into(),
        })?;
        let mut s = thread.join().map_err(|_| RecordError::Thread {
            message: "the recorder thread panicked".into(),
        })??;
        s.file_bytes = std::fs::metadata(&s.path).map_or(0, |m| m.len());
        Ok(s)
    }
}

/// One line for the terminal: what was recorded, and any loss.
#[must_use]
pub fn summary_line(s: &RecordSummary) -> String {
    let mut line = format!(
        "recorded {} messages on {} topics to {} ({:.1} MB)",
        s.messages,
        s.topics.iter().filter(|t| t.messages > 0).count(),
        s.path.display(),
        s.file_bytes as f64 / 1e6
    );
    if s.lost > 0 {
        use std::fmt::Write as _;
        let _ = write!(line, "; WARNING: {} messages lost or missing (", s.lost);
        for t in s.topics.iter().filter(|t| t.gaps + t.receive_errors > 0) {
            let _ = write!(
                line,
                "{}: {} gaps, {} errors; ",
                t.topic, t.gaps, t.receive_errors
            );
        }
        line.push(')');
    }
    line
}

/// Checks a whole MCAP file's checksums before anything reads its messages: the data section's
/// CRC (every record up to the data end, chunks as written, so no corrupted chunk is ever
/// decompressed), the summary section's, and that no record claims to be longer than the
/// file. The mcap crate's message stream checks none of these by default: a zeroed message
/// index (a record the stream skips) replayed as if nothing had happened, and a zeroed stretch
/// of a chunk asked it for an allocation of exabytes, which aborts the process.
///
/// # Errors
/// The reader's message (a CRC mismatch with both values, a record too large, an unexpected
/// end, bad magic) for the first problem found.
pub fn check_integrity(bytes: &[u8]) -> Result<(), String> {
    use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_emit_chunks(true)
            .with_validate_data_section_crc(true)
            .with_validate_summary_section_crc(true)
            .with_record_length_limit(bytes.len()),
    );
    let mut at = 0usize;
    let mut data_crc = false;
    let mut summary_crc = false;
    while let Some(event) = reader.next_event() {
        let want = match event.map_err(|e| e.to_string())? {
            LinearReadEvent::ReadRequest(n) => n.min(bytes.len() - at),
            LinearReadEvent::Record { data, opcode } => {
                // A zero CRC means "not computed": this slp always writes both, so a zero is
                // a corrupted field, not an old file.
                let crc_at = |off: usize| {
                    data.get(off..off + 4)
                        .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                };
                if opcode == mcap::records::op::DATA_END {
                    data_crc = crc_at(0).is_some_and(|c| c != 0);
                } else if opcode == mcap::records::op::FOOTER {
                    summary_crc = crc_at(16).is_some_and(|c| c != 0);
                }
                continue;
            }
        };
        reader.insert(want).copy_from_slice(&bytes[at..at + want]);
        reader.notify_read(want);
        at += want;
    }
    if !data_crc {
        return Err("the data end record has no data section CRC".into());
    }
    if !summary_crc {
        return Err("the footer has no summary section CRC".into());
    }
    Ok(())
}

/// Copies the recording `src` to `dst`, letting `edit` change each message's bytes (given its
/// index in the file and its topic): for tests that tamper with a recording, and for trimming.
///
/// # Errors
/// [`RecordError::File`] when `src` is not readable MCAP or `dst` cannot be written.
pub fn rewrite(
    src: &Path,
    dst: &Path,
    mut edit: impl FnMut(usize, &str, &mut Vec<u8>),
) -> Result<u64, RecordError> {
    let bytes = std::fs::read(src).map_err(|e| RecordError::File {
        path: src.to_path_buf(),
        message: e.to_string(),
    })?;
    let rerr = |e: mcap::McapError| RecordError::File {
        path: src.to_path_buf(),
        message: e.to_string(),
    };
    check_integrity(&bytes).map_err(|message| RecordError::File {
        path: src.to_path_buf(),
        message,
    })?;
    let werr = file_err(dst);
    let file = File::create(dst).map_err(|e| RecordError::File {
        path: dst.to_path_buf(),
        message: e.to_string(),
    })?;
    let mut w = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .profile("")
        .create(BufWriter::new(file))
        .map_err(&werr)?;
    let mut channels: BTreeMap<u16, u16> = BTreeMap::new();
    let mut n = 0u64;
    for (i, m) in mcap::MessageStream::new(&bytes).map_err(rerr)?.enumerate() {
        let m = m.map_err(rerr)?;
        let ch = match channels.get(&m.channel.id) {
            Some(c) => *c,
            None => {
                let schema = match &m.channel.schema {
                    Some(s) => w.add_schema(&s.name, &s.encoding, &s.data).map_err(&werr)?,
                    None => 0,
                };
                let c = w
                    .add_channel(
                        schema,
                        &m.channel.topic,
                        &m.channel.message_encoding,
                        &m.channel.metadata,
                    )
                    .map_err(&werr)?;
                channels.insert(m.channel.id, c);
                c
            }
        };
        let mut data = m.data.into_owned();
        edit(i, &m.channel.topic, &mut data);
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: ch,
                sequence: m.sequence,
                log_time: m.log_time,
                publish_time: m.publish_time,
            },
            &data,
        )
        .map_err(&werr)?;
        n += 1;
    }
    w.finish().map_err(&werr)?;
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small MCAP file written the way the recorder writes one: zstd chunks, three channels.
    fn small_recording() -> Vec<u8> {
        let mut w = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .profile("")
            .chunk_size(Some(256))
            .create(std::io::Cursor::new(Vec::new()))
            .unwrap();
        let chans: Vec<u16> = ["a", "b", "c"]
            .iter()
            .map(|t| w.add_channel(0, t, "slp", &BTreeMap::new()).unwrap())
            .collect();
        for i in 0u64..40 {
            let data: Vec<u8> = (0..24).map(|j| (i * 7 + j) as u8).collect();
            let header = mcap::records::MessageHeader {
                channel_id: chans[(i % 3) as usize],
                sequence: i as u32,
                log_time: i,
                publish_time: i,
            };
            w.write_to_known_channel(&header, &data).unwrap();
        }
        w.finish().unwrap();
        w.into_inner().into_inner()
    }

    #[test]
    fn every_corrupted_byte_of_a_recording_is_found() {
        let good = small_recording();
        assert_eq!(check_integrity(&good), Ok(()));
        assert!(good.len() > 1000, "{} bytes", good.len());
        // Every byte in turn, inverted: magic, records, chunks, indexes, summary, footer.
        for i in 0..good.len() {
            let mut bad = good.clone();
            bad[i] ^= 0xff;
            assert!(check_integrity(&bad).is_err(), "byte {i} of {}", good.len());
        }
        // Cut anywhere.
        for n in [0, 1, 8, 9, good.len() / 2, good.len() - 9, good.len() - 1] {
            let e = check_integrity(&good[..n]).unwrap_err();
            assert!(!e.is_empty(), "cut at {n}");
        }
        // A CRC that was never written (zero) is refused, not skipped: this slp writes both.
        for (data, summary, missing) in [
            (false, true, "no data section CRC"),
            (true, false, "no summary section CRC"),
        ] {
            let mut w = mcap::WriteOptions::new()
                .calculate_data_section_crc(data)
                .calculate_summary_section_crc(summary)
                .create(std::io::Cursor::new(Vec::new()))
                .unwrap();
            w.finish().unwrap();
            let bytes = w.into_inner().into_inner();
            let e = check_integrity(&bytes).unwrap_err();
            assert!(e.contains(missing), "{e}");
        }
    }

    #[test]
    fn gaps_count_missing_numbers_not_repeats() {
        let mut g = GapCheck::default();
        for v in [1, 2, 2, 3, 3, 3, 4] {
            g.see(v);
        }
        assert_eq!(g.gaps, 0, "repeats (heartbeats) are not losses");
        for v in [7, 8, 10] {
            g.see(v);
        }
        // 5 and 6 missing, then 9.
        assert_eq!(g.gaps, 3);
        // An old number seen late neither counts nor moves the counter back.
        g.see(2);
        g.see(11);
        assert_eq!(g.gaps, 3);
    }

    #[test]
    fn the_summary_line_warns_of_losses() {
        let topic = |gaps| TopicSummary {
            topic: "slp/x/joint_state".into(),
            type_name: "slp::JointStateMsg".into(),
            messages: 10,
            bytes: 1840,
            gaps,
            receive_errors: 0,
        };
        let mut s = RecordSummary {
            path: PathBuf::from("/tmp/x.mcap"),
            messages: 10,
            topics: vec![topic(0)],
            lost: 0,
            wall_s: 1.0,
            file_bytes: 2_000_000,
        };
        assert!(
            !summary_line(&s).contains("WARNING"),
            "{}",
            summary_line(&s)
        );
        s.topics = vec![topic(4)];
        s.lost = 4;
        let line = summary_line(&s);
        assert!(
            line.contains("WARNING: 4 messages lost") && line.contains("joint_state: 4 gaps"),
            "{line}"
        );
    }
}
