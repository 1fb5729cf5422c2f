//! `slp replay FILE.mcap`: re-runs the mission planner and the perception node on the inputs a
//! `slp run --record` file holds and checks that what they publish matches the recording, so a
//! run seen in the field can be reproduced at a desk.
//!
//! Each node under test runs as it does in `slp run` (the same library code, on a thread, over
//! real iceoryx2 services of a fresh instance `replay-<pid>-<k>-<part>`); the replayer plays its
//! peers from the recording:
//!
//! - **Perception**: for each recorded perception request, the replayer publishes the scene
//!   snapshot the recorded answer was rendered from (the `sim/scene` message whose stamp is the
//!   answer's frame stamp; otherwise the newest recorded before the request), then the request,
//!   and compares perception's object list, answer and camera frame with the recorded ones.
//! - **Planner**: the real mission planner runs against a replayed control node and perception
//!   node. Each trajectory or perception request it publishes is compared with the next one
//!   recorded; then the replayer answers with what followed it in the recording: for a
//!   trajectory its acknowledgement and the joint states and control statuses of the control
//!   ticks up to the status the planner waits for (done and settled, refused, faulted or
//!   stopped), tick by tick; for a request its object list and answer.
//!
//! Payloads are compared byte for byte, decoded field by field to report a divergence. No
//! payload field compared holds a wall-clock time (every stamp is the arm's simulated clock)
//! except `PerceptionRequestMsg::stamp_ns` ("when it was asked"), which is not compared. The
//! recording's `log_time`s are not compared either. The first divergence of each part is
//! reported with the recorded message's index in the file, its topic and the differing fields.
//!
//! Exit status: 0 when both parts match, [`EXIT_DIVERGED`] on a divergence, [`EXIT_BAD_FILE`]
//! for a file that is not a readable slp recording, [`EXIT_FAILED`] when the replay itself
//! cannot run.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::{PortFactory as _, ZeroCopySend};
use serde::Serialize;
use slp_sim::scenario::Scenario;

use crate::ipc::messages::{
    AfterTrajectory, ControlMode, ControlStatusMsg, FrameHeaderMsg, JointStateMsg, ObjectListMsg,
    PerceptionAckMsg, PerceptionRequestMsg, SimSceneMsg, TrajectoryMsg,
};
use crate::ipc::ports::TrajectoryAckMsg;
use crate::ipc::send_now;
use crate::ipc::{IpcError, Names, Shutdown, Svc, TopicKind, create_node, open_topic};
use crate::record::wire::{self, Wire};
use crate::record::{RUN_TOPIC, RecordSummary, RunMeta};

/// Exit status: an output differs from the recording.
pub const EXIT_DIVERGED: u8 = 1;
/// Exit status: the file is not a readable slp recording.
pub const EXIT_BAD_FILE: u8 = 2;
/// Exit status: the replay could not run (services, threads).
pub const EXIT_FAILED: u8 = 3;

/// Control ticks published per millisecond while replaying a trajectory to the planner (its
/// joint-state queue of 2048 then holds over a tenth of a second of them).
const TICKS_PER_MS: usize = 16;

/// `slp replay` arguments.
#[derive(clap::Args, Debug, Clone)]
pub struct ReplayArgs {
    /// The recording (`slp run --record FILE.mcap`).
    pub file: PathBuf,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
    /// Replay only one node.
    #[arg(long, value_enum, default_value_t = Part::Both)]
    pub only: Part,
    /// The scenario file, when the recording names a file it does not hold (checked against the
    /// recorded scenario).
    #[arg(long, value_name = "FILE|NAME")]
    pub scenario: Option<String>,
}

/// Which node to replay.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Part {
    /// Perception, then the planner.
    Both,
    /// The mission planner.
    Planner,
    /// The perception node.
    Perception,
}

/// What can go wrong.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReplayError {
    /// Not a readable slp recording.
    #[error("{path}: {message}")]
    BadFile {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The replay could not run.
    #[error("replay: {message}")]
    Failed {
        /// What failed.
        message: String,
    },
}

impl From<IpcError> for ReplayError {
    fn from(e: IpcError) -> Self {
        Self::Failed {
            message: e.to_string(),
        }
    }
}

/// A recorded message: its index in the file (0-based, every channel) and its payload.
#[derive(Debug, Clone)]
pub struct Rec<T> {
    /// Index in the file.
    pub index: usize,
    /// The payload.
    pub msg: T,
}

/// A camera frame: header and pixels.
pub type Frame = (FrameHeaderMsg, Vec<u8>);

/// A recording, decoded.
#[derive(Debug, Clone)]
pub struct Recording {
    /// The run's description.
    pub meta: RunMeta,
    /// The recorder's summary (absent when the run was cut short).
    pub summary: Option<RecordSummary>,
    /// Messages per topic (service name).
    pub counts: BTreeMap<String, u64>,
    /// Messages in the file.
    pub messages: usize,
    /// Trajectories.
    pub trajectories: Vec<Rec<TrajectoryMsg>>,
    /// Perception requests.
    pub requests: Vec<Rec<PerceptionRequestMsg>>,
    /// Trajectory acknowledgements.
    pub traj_acks: Vec<Rec<TrajectoryAckMsg>>,
    /// Joint states.
    pub joints: Vec<Rec<JointStateMsg>>,
    /// Control statuses.
    pub statuses: Vec<Rec<ControlStatusMsg>>,
    /// Object lists.
    pub objects: Vec<Rec<ObjectListMsg>>,
    /// Perception answers.
    pub perception_acks: Vec<Rec<PerceptionAckMsg>>,
    /// Scene snapshots.
    pub scenes: Vec<Rec<SimSceneMsg>>,
    /// Camera frames.
    pub frames: Vec<Rec<Frame>>,
}

fn bad(path: &Path, message: impl Into<String>) -> ReplayError {
    ReplayError::BadFile {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

/// Message `index` of `topic` as a recorded `T`, or a bad-file error naming both.
fn decode<T: Wire>(
    path: &Path,
    index: usize,
    topic: &str,
    data: &[u8],
) -> Result<Rec<T>, ReplayError> {
    let msg = T::from_bytes(data).ok_or_else(|| {
        bad(
            path,
            format!(
                "message {index} on {topic}: {} bytes, a {} has {}",
                data.len(),
                T::TYPE,
                T::SIZE
            ),
        )
    })?;
    Ok(Rec { index, msg })
}

/// Reads and decodes a recording.
///
/// # Errors
/// [`ReplayError::BadFile`] for an unreadable, truncated or corrupted file, a file that is not
/// MCAP, or an MCAP file that is not an slp recording.
pub fn read_recording(path: &Path) -> Result<Recording, ReplayError> {
    let bytes = std::fs::read(path).map_err(|e| bad(path, format!("cannot read: {e}")))?;
    const MAGIC: &[u8] = b"\x89MCAP0\r\n";
    if !bytes.starts_with(MAGIC) {
        return Err(bad(path, "not an MCAP file (no MCAP magic at the start)"));
    }
    crate::record::check_integrity(&bytes)
        .map_err(|e| bad(path, format!("MCAP: {e} (truncated or corrupted)")))?;
    let stream = mcap::MessageStream::new_with_options(
        &bytes,
        mcap::read::Options::ValidateChunkCrcs.into(),
    )
    .map_err(|e| bad(path, format!("MCAP: {e}")))?;
    let mut meta: Option<RunMeta> = None;
    let mut summary = None;
    let mut prefix = String::new();
    let mut rec = Recording {
        meta: RunMeta {
            format: 0,
            slp_version: String::new(),
            instance: String::new(),
            scenario_name: String::new(),
            scenario: String::new(),
            scenario_toml: None,
            seed: 0,
            peer_timeout_s: 0.0,
            started_unix_ns: 0,
            faults: Vec::new(),
        },
        summary: None,
        counts: BTreeMap::new(),
        messages: 0,
        trajectories: Vec::new(),
        requests: Vec::new(),
        traj_acks: Vec::new(),
        joints: Vec::new(),
        statuses: Vec::new(),
        objects: Vec::new(),
        perception_acks: Vec::new(),
        scenes: Vec::new(),
        frames: Vec::new(),
    };
    for (index, m) in stream.enumerate() {
        let m = m.map_err(|e| {
            bad(
                path,
                format!("MCAP, after {index} messages: {e} (truncated or corrupted)"),
            )
        })?;
        rec.messages = index + 1;
        let topic = m.channel.topic.as_str();
        *rec.counts.entry(topic.to_owned()).or_insert(0) += 1;
        if topic == RUN_TOPIC {
            if meta.is_none() {
                let v: RunMeta = serde_json::from_slice(&m.data).map_err(|e| {
                    bad(
                        path,
                        format!("message {index} on {RUN_TOPIC}: not a run description: {e}"),
                    )
                })?;
                if v.format != crate::record::FORMAT {
                    return Err(bad(
                        path,
                        format!(
                            "recording format {}, this slp reads {}",
                            v.format,
                            crate::record::FORMAT
                        ),
                    ));
                }
                prefix = format!("slp/{}/", v.instance);
                meta = Some(v);
            } else {
                summary = serde_json::from_slice::<RecordSummary>(&m.data).ok();
            }
            continue;
        }
        if meta.is_none() {
            return Err(bad(
                path,
                format!(
                    "message {index} on {topic} comes before the run description: not an slp recording"
                ),
            ));
        }
        let Some(sub) = topic.strip_prefix(&prefix) else {
            continue;
        };
        let d: &[u8] = &m.data;
        match sub {
            p if p == TopicKind::Trajectory.path() => {
                rec.trajectories.push(decode(path, index, topic, d)?)
            }
            p if p == TopicKind::PerceptionRequest.path() => {
                rec.requests.push(decode(path, index, topic, d)?)
            }
            p if p == TopicKind::TrajectoryAck.path() => {
                rec.traj_acks.push(decode(path, index, topic, d)?)
            }
            p if p == TopicKind::JointState.path() => {
                rec.joints.push(decode(path, index, topic, d)?)
            }
            p if p == TopicKind::ControlStatus.path() => {
                rec.statuses.push(decode(path, index, topic, d)?)
            }
            p if p == TopicKind::Objects.path() => rec.objects.push(decode(path, index, topic, d)?),
            p if p == TopicKind::PerceptionAck.path() => {
                rec.perception_acks.push(decode(path, index, topic, d)?)
            }
            p if p == TopicKind::SimScene.path() => rec.scenes.push(decode(path, index, topic, d)?),
            p if p == TopicKind::CameraFrame.path() => {
                let h: FrameHeaderMsg = FrameHeaderMsg::get(d)
                    .ok_or_else(|| bad(path, format!("message {index} on {topic}: too short")))?;
                let pixels = d.get(FrameHeaderMsg::SIZE..).unwrap_or_default();
                if pixels.len() != h.byte_len() {
                    return Err(bad(
                        path,
                        format!(
                            "message {index} on {topic}: a {}x{} frame with {} pixel bytes",
                            h.width_px,
                            h.height_px,
                            pixels.len()
                        ),
                    ));
                }
                rec.frames.push(Rec {
                    index,
                    msg: (h, pixels.to_vec()),
                });
            }
            _ => {}
        }
    }
    rec.meta = meta.ok_or_else(|| {
        bad(
            path,
            format!("no run description on {RUN_TOPIC}: not an slp recording"),
        )
    })?;
    rec.summary = summary;
    Ok(rec)
}

/// The recorded scenario, rebuilt (from its file text or the built-in of its name, or from
/// `arg`) and checked against the recorded one.
///
/// # Errors
/// [`ReplayError::BadFile`] when it cannot be rebuilt or differs from the recorded one.
pub fn scenario_of(
    path: &Path,
    meta: &RunMeta,
    arg: Option<&str>,
) -> Result<Scenario, ReplayError> {
    let s = match (arg, &meta.scenario_toml) {
        (Some(a), _) => Scenario::resolve(a),
        (None, Some(text)) => Scenario::from_toml_str(text, &meta.scenario_name),
        (None, None) => Scenario::builtin(&meta.scenario_name),
    }
    .map_err(|e| {
        bad(
            path,
            format!("the recorded scenario {}: {e}", meta.scenario_name),
        )
    })?;
    let json = serde_json::to_string(&s).unwrap_or_default();
    if json != meta.scenario {
        return Err(bad(
            path,
            format!(
                "the scenario {} at hand is not the one recorded (pass the recorded file with --scenario)",
                s.name
            ),
        ));
    }
    Ok(s)
}

/// One field that differs.
#[derive(Debug, Clone, Serialize, PartialEq, Eq)]
pub struct FieldDiff {
    /// Field path (`objects[0].pose[0]`).
    pub field: String,
    /// In the recording.
    pub recorded: String,
    /// In the replay.
    pub replayed: String,
}

/// The first divergence of a part.
#[derive(Debug, Clone, Serialize, PartialEq, Eq)]
pub struct Divergence {
    /// Index of the recorded message in the file (none when the replay produced a message the
    /// recording does not have).
    pub index: Option<usize>,
    /// Its topic (service name of the recorded instance).
    pub topic: String,
    /// What differs, in a sentence.
    pub what: String,
    /// The fields that differ (at most 20).
    pub fields: Vec<FieldDiff>,
}

/// The replay of one node.
#[derive(Debug, Clone, Serialize)]
pub struct PartReport {
    /// Which node.
    pub part: &'static str,
    /// Outputs compared with the recording.
    pub compared: u64,
    /// Recorded inputs published to it.
    pub published: u64,
    /// The first divergence, if any.
    pub divergence: Option<Divergence>,
    /// What the node itself reported at the end.
    pub result: String,
    /// Wall time, s.
    pub wall_s: f64,
}

/// The report of `slp replay`.
#[derive(Debug, Clone, Serialize)]
pub struct ReplayReport {
    /// The file.
    pub file: PathBuf,
    /// Scenario name.
    pub scenario: String,
    /// Messages in the file.
    pub messages: usize,
    /// Messages per topic.
    pub counts: BTreeMap<String, u64>,
    /// Losses the recorder reported (None: no summary in the file).
    pub recorded_lost: Option<u64>,
    /// Perception's replay.
    pub perception: Option<PartReport>,
    /// The planner's replay.
    pub planner: Option<PartReport>,
    /// Every replayed output matched.
    pub matched: bool,
}

fn diverge<T: Wire>(
    index: Option<usize>,
    topic: String,
    what: String,
    rec: &T,
    got: &T,
) -> Divergence {
    Divergence {
        index,
        topic,
        what,
        fields: wire::diff(rec, got)
            .into_iter()
            .take(20)
            .map(|(field, recorded, replayed)| FieldDiff {
                field,
                recorded,
                replayed,
            })
            .collect(),
    }
}

fn fresh_names(part: &str) -> Result<Names, ReplayError> {
    static K: AtomicU64 = AtomicU64::new(0);
    let k = K.fetch_add(1, Ordering::Relaxed);
    Ok(Names::new(&format!(
        "replay-{}-{k}-{part}",
        std::process::id()
    ))?)
}

struct Out<T: std::fmt::Debug + ZeroCopySend + Copy + 'static> {
    publisher: Publisher<Svc, T, ()>,
    wake: Notifier<Svc>,
    topic: String,
}

impl<T: std::fmt::Debug + ZeroCopySend + Copy + 'static> Out<T> {
    fn new(
        node: &iceoryx2::node::Node<Svc>,
        names: &Names,
        topic: TopicKind,
        buffer: usize,
    ) -> Result<(Self, crate::ipc::Topic<T>), ReplayError> {
        let service = crate::record::open_topic_with_buffer::<T>(node, names, topic, buffer)?;
        let publisher = service
            .publisher_builder()
            .create()
            .map_err(|e| ReplayError::Failed {
                message: format!("publisher on {}: {e}", names.path(topic)),
            })?;
        let wake = crate::ipc::open_event(node, names, topic)?
            .notifier_builder()
            .create()
            .map_err(|e| ReplayError::Failed {
                message: format!("notifier on {}: {e}", names.path(topic)),
            })?;
        Ok((
            Self {
                publisher,
                wake,
                topic: names.path(topic),
            },
            service,
        ))
    }

    fn send(&self, v: T) -> Result<(), ReplayError> {
        if !send_now(&self.publisher, v) {
            return Err(ReplayError::Failed {
                message: format!("cannot send on {}", self.topic),
            });
        }
        let _ = self.wake.notify();
        Ok(())
    }
}

fn subscriber<T: std::fmt::Debug + ZeroCopySend + Copy + 'static>(
    node: &iceoryx2::node::Node<Svc>,
    names: &Names,
    topic: TopicKind,
) -> Result<Subscriber<Svc, T, ()>, ReplayError> {
    open_topic::<T>(node, names, topic)?
        .subscriber_builder()
        .buffer_size(topic.qos().buffer)
        .create()
        .map_err(|e| ReplayError::Failed {
            message: format!("subscriber on {}: {e}", names.path(topic)),
        })
}

fn wait_for(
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

/// Replays the perception node: the recorded scenes and requests in, its object lists,
/// answers and frames compared.
///
/// # Errors
/// [`ReplayError::Failed`] when the services or the node cannot run.
pub fn replay_perception(rec: &Recording, scenario: &Scenario) -> Result<PartReport, ReplayError> {
    let start = Instant::now();
    let timeout = Duration::from_secs_f64(rec.meta.peer_timeout_s.clamp(1.0, 600.0));
    let names = fresh_names("perception")?;
    let node = create_node(&names, "replayer")?;
    let (requests, req_service) =
        Out::<PerceptionRequestMsg>::new(&node, &names, TopicKind::PerceptionRequest, 0)?;
    let (scenes, scene_service) = Out::<SimSceneMsg>::new(&node, &names, TopicKind::SimScene, 0)?;
    let objects = subscriber::<ObjectListMsg>(&node, &names, TopicKind::Objects)?;
    let acks = subscriber::<PerceptionAckMsg>(&node, &names, TopicKind::PerceptionAck)?;
    let frames = crate::record::open_frames(&node, &names)?
        .subscriber_builder()
        .create()
        .map_err(|e| ReplayError::Failed {
            message: format!("frame subscriber: {e}"),
        })?;
    let stop = Shutdown::new();
    let thread = {
        let names = names.clone();
        let stop = stop.clone();
        let s = scenario.clone();
        let faults = recorded_faults(&rec.meta)?;
        let seed = rec.meta.seed;
        std::thread::Builder::new()
            .name("slp-replay-perception".into())
            .spawn(move || {
                crate::nodes::perception::run_sim_perception_with_faults(
                    &names, &stop, &s, timeout, &faults, seed,
                )
            })
            .map_err(|e| ReplayError::Failed {
                message: e.to_string(),
            })?
    };
    let result = (|| -> Result<(u64, u64, Option<Divergence>), ReplayError> {
        wait_for(timeout, "the perception node's subscribers", || {
            req_service.dynamic_config().number_of_subscribers() > 0
                && scene_service.dynamic_config().number_of_subscribers() > 0
        })?;
        let rtopic = |k: TopicKind| format!("slp/{}/{}", rec.meta.instance, k.path());
        let mut compared = 0u64;
        let mut published = 0u64;
        let mut last_scene: Option<SimSceneMsg> = None;
        for r in &rec.requests {
            let seq = r.msg.seq;
            let recorded_ack = rec.perception_acks.iter().find(|a| a.msg.seq == seq);
            let scene = recorded_ack
                .filter(|a| a.msg.frame_stamp_ns != 0)
                .and_then(|a| {
                    rec.scenes
                        .iter()
                        .find(|s| s.msg.stamp_ns == a.msg.frame_stamp_ns)
                })
                .or_else(|| rec.scenes.iter().rev().find(|s| s.index < r.index));
            if let Some(s) = scene
                && last_scene != Some(s.msg)
            {
                scenes.send(s.msg)?;
                last_scene = Some(s.msg);
                published += 1;
            }
            requests.send(r.msg)?;
            published += 1;
            // Its answer (the object list and the frame come before it).
            let asked = Instant::now();
            let mut got_objects = Vec::new();
            let mut got_frames: Vec<Frame> = Vec::new();
            let ack = loop {
                while let Ok(Some(s)) = objects.receive() {
                    got_objects.push(*s.payload());
                }
                while let Ok(Some(s)) = frames.receive() {
                    got_frames.push((*s.user_header(), s.payload().to_vec()));
                }
                let mut found = None;
                while let Ok(Some(s)) = acks.receive() {
                    if s.payload().seq == seq {
                        found = Some(*s.payload());
                    }
                }
                if let Some(a) = found {
                    break Some(a);
                }
                if asked.elapsed() > timeout {
                    break None;
                }
                std::thread::sleep(Duration::from_micros(200));
            };
            while let Ok(Some(s)) = objects.receive() {
                got_objects.push(*s.payload());
            }
            while let Ok(Some(s)) = frames.receive() {
                got_frames.push((*s.user_header(), s.payload().to_vec()));
            }
            // Frames.
            for (h, px) in &got_frames {
                compared += 1;
                let Some(f) = rec.frames.iter().find(|f| f.msg.0.seq == h.seq) else {
                    return Ok((
                        compared,
                        published,
                        Some(Divergence {
                            index: None,
                            topic: rtopic(TopicKind::CameraFrame),
                            what: format!(
                                "request {seq}: perception published frame {} which the recording does not have",
                                h.seq
                            ),
                            fields: Vec::new(),
                        }),
                    ));
                };
                if f.msg.0 != *h {
                    return Ok((
                        compared,
                        published,
                        Some(diverge(
                            Some(f.index),
                            rtopic(TopicKind::CameraFrame),
                            format!("request {seq}: frame {} header", h.seq),
                            &f.msg.0,
                            h,
                        )),
                    ));
                }
                let differing = f.msg.1.iter().zip(px).filter(|(a, b)| a != b).count();
                if differing > 0 || f.msg.1.len() != px.len() {
                    return Ok((
                        compared,
                        published,
                        Some(Divergence {
                            index: Some(f.index),
                            topic: rtopic(TopicKind::CameraFrame),
                            what: format!(
                                "request {seq}: frame {}: {differing} of {} pixels differ",
                                h.seq,
                                px.len()
                            ),
                            fields: Vec::new(),
                        }),
                    ));
                }
            }
            // The object list.
            let recorded_list = rec.objects.iter().find(|o| o.msg.request_seq == seq);
            let got_list = got_objects.iter().find(|o| o.request_seq == seq);
            match (recorded_list, got_list) {
                (Some(a), Some(b)) => {
                    compared += 1;
                    if a.msg != *b {
                        return Ok((
                            compared,
                            published,
                            Some(diverge(
                                Some(a.index),
                                rtopic(TopicKind::Objects),
                                format!("the object list answering request {seq}"),
                                &a.msg,
                                b,
                            )),
                        ));
                    }
                }
                (Some(a), None) => {
                    return Ok((
                        compared,
                        published,
                        Some(Divergence {
                            index: Some(a.index),
                            topic: rtopic(TopicKind::Objects),
                            what: format!(
                                "request {seq}: the recording has an object list, the replay none"
                            ),
                            fields: Vec::new(),
                        }),
                    ));
                }
                (None, Some(_)) => {
                    return Ok((
                        compared,
                        published,
                        Some(Divergence {
                            index: Some(r.index),
                            topic: rtopic(TopicKind::Objects),
                            what: format!(
                                "request {seq}: the replay published an object list, the recording has none"
                            ),
                            fields: Vec::new(),
                        }),
                    ));
                }
                (None, None) => {}
            }
            // The answer.
            match (recorded_ack, ack) {
                (Some(a), Some(b)) => {
                    compared += 1;
                    if a.msg != b {
                        return Ok((
                            compared,
                            published,
                            Some(diverge(
                                Some(a.index),
                                rtopic(TopicKind::PerceptionAck),
                                format!("the answer to request {seq}"),
                                &a.msg,
                                &b,
                            )),
                        ));
                    }
                }
                (Some(a), None) => {
                    return Ok((
                        compared,
                        published,
                        Some(Divergence {
                            index: Some(a.index),
                            topic: rtopic(TopicKind::PerceptionAck),
                            what: format!(
                                "request {seq}: perception did not answer within {:.0} s",
                                timeout.as_secs_f64()
                            ),
                            fields: Vec::new(),
                        }),
                    ));
                }
                (None, Some(_)) => {
                    return Ok((
                        compared,
                        published,
                        Some(Divergence {
                            index: Some(r.index),
                            topic: rtopic(TopicKind::PerceptionAck),
                            what: format!(
                                "request {seq}: the replay answered, the recording has no answer"
                            ),
                            fields: Vec::new(),
                        }),
                    ));
                }
                (None, None) => {}
            }
        }
        Ok((compared, published, None))
    })();
    stop.request();
    let outcome = thread.join();
    let (compared, published, divergence) = result?;
    let result = match outcome {
        Ok(Ok(o)) => format!(
            "{} requests ({} observe, {} marker, {} calibrate), {} failed, {} frames",
            o.requests, o.observe, o.marker, o.calibrate, o.failures, o.frames
        ),
        Ok(Err(e)) => format!("the perception node failed: {e}"),
        Err(_) => "the perception thread panicked".to_owned(),
    };
    Ok(PartReport {
        part: "perception",
        compared,
        published,
        divergence,
        result,
        wall_s: start.elapsed().as_secs_f64(),
    })
}

/// A planner output.
#[derive(Debug, Clone)]
enum Output {
    Trajectory(Box<TrajectoryMsg>),
    Request(PerceptionRequestMsg),
}

/// Whether `s` ends the planner's wait on trajectory `seq` (as `IpcWorld` decides it).
fn ends_wait(s: &ControlStatusMsg, seq: u64) -> bool {
    s.last_rejected_seq == seq
        || matches!(
            s.control_mode(),
            ControlMode::Faulted | ControlMode::Stopped
        )
        || (s.is_done(seq) && s.last_settled_seq == seq)
}

/// Replays the mission planner: its trajectories and perception requests compared, each
/// answered with what followed it in the recording.
///
/// # Errors
/// [`ReplayError::Failed`] when the services or the planner cannot run.
pub fn replay_planner(rec: &Recording, scenario: &Scenario) -> Result<PartReport, ReplayError> {
    use crate::nodes::mission::{MissionOptions, run_mission};
    let start = Instant::now();
    let timeout = Duration::from_secs_f64(rec.meta.peer_timeout_s.clamp(1.0, 600.0));
    let names = fresh_names("planner")?;
    let node = create_node(&names, "replayer")?;
    let (joints, joint_service) = Out::<JointStateMsg>::new(
        &node,
        &names,
        TopicKind::JointState,
        crate::ipc::JOINT_STATE_BUFFER,
    )?;
    let (statuses, status_service) = Out::<ControlStatusMsg>::new(
        &node,
        &names,
        TopicKind::ControlStatus,
        crate::record::RECORD_BUFFER,
    )?;
    let (traj_acks, ack_service) =
        Out::<TrajectoryAckMsg>::new(&node, &names, TopicKind::TrajectoryAck, 0)?;
    let (objects, objects_service) =
        Out::<ObjectListMsg>::new(&node, &names, TopicKind::Objects, 0)?;
    let (answers, answer_service) =
        Out::<PerceptionAckMsg>::new(&node, &names, TopicKind::PerceptionAck, 0)?;
    let trajectories = subscriber::<TrajectoryMsg>(&node, &names, TopicKind::Trajectory)?;
    let requests = subscriber::<PerceptionRequestMsg>(&node, &names, TopicKind::PerceptionRequest)?;
    let stop = Shutdown::new();
    let done = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let thread = {
        let names = names.clone();
        let stop = stop.clone();
        let s = scenario.clone();
        let done = done.clone();
        let mut exec = slp_planner::executor::ExecConfig::default();
        exec.rrt.seed = rec.meta.seed;
        let opts = MissionOptions {
            peer_timeout: timeout,
            exec,
            progress: false,
            faults: recorded_faults(&rec.meta)?,
        };
        std::thread::Builder::new()
            .name("slp-replay-planner".into())
            .spawn(move || {
                let r = run_mission(&s, &names, &stop, &opts);
                done.store(true, Ordering::Release);
                r
            })
            .map_err(|e| ReplayError::Failed {
                message: e.to_string(),
            })?
    };
    let rtopic = |k: TopicKind| format!("slp/{}/{}", rec.meta.instance, k.path());
    let result = (|| -> Result<(u64, u64, Option<Divergence>), ReplayError> {
        wait_for(timeout, "the planner's subscribers", || {
            [
                joint_service.dynamic_config().number_of_subscribers(),
                status_service.dynamic_config().number_of_subscribers(),
                ack_service.dynamic_config().number_of_subscribers(),
                objects_service.dynamic_config().number_of_subscribers(),
                answer_service.dynamic_config().number_of_subscribers(),
            ]
            .iter()
            .all(|&n| n > 0)
        })?;
        let total = rec.trajectories.len() + rec.requests.len();
        let mut seen_traj = vec![false; rec.trajectories.len()];
        let mut seen_req = vec![false; rec.requests.len()];
        let mut published = 0u64;
        let mut compared = 0u64;
        // Before the first trajectory starts: the arm at rest, as the planner found it (the
        // lockstep loop does not tick until then).
        let first_start = rec
            .statuses
            .iter()
            .find(|s| s.msg.last_started_seq != 0)
            .map_or(u64::MAX, |s| s.msg.tick);
        let mut boundary = 0u64;
        let mut last_joint: Option<u64> = None;
        for j in rec.joints.iter().filter(|j| j.msg.tick < first_start) {
            if last_joint.is_none_or(|t| j.msg.tick > t) {
                joints.send(j.msg)?;
                last_joint = Some(j.msg.tick);
                boundary = boundary.max(j.msg.tick);
                published += 1;
            }
        }
        for s in rec.statuses.iter().filter(|s| s.msg.tick < first_start) {
            statuses.send(s.msg)?;
            boundary = boundary.max(s.msg.tick);
            published += 1;
        }
        // The planner's outputs one by one (it waits for the answer to each before the next),
        // each matched with the recorded one of the same kind and number: the recorder polls
        // its queues in turn, so its log order of two topics is not always the planner's.
        let mut n = 0usize;
        loop {
            let asked = Instant::now();
            let got = loop {
                if let Ok(Some(s)) = trajectories.receive() {
                    break Some(Output::Trajectory(Box::new(*s.payload())));
                }
                if let Ok(Some(s)) = requests.receive() {
                    break Some(Output::Request(*s.payload()));
                }
                if (done.load(Ordering::Acquire) && asked.elapsed() > Duration::from_millis(200))
                    || asked.elapsed() > timeout * 2
                {
                    break None;
                }
                std::thread::sleep(Duration::from_micros(100));
            };
            let Some(got) = got else {
                // The planner has ended (or fell silent): every recorded output must have come.
                let missing = rec
                    .trajectories
                    .iter()
                    .zip(&seen_traj)
                    .filter(|(_, s)| !**s)
                    .map(|(t, _)| {
                        (
                            t.index,
                            TopicKind::Trajectory,
                            format!("trajectory {}", t.msg.seq),
                        )
                    })
                    .chain(
                        rec.requests
                            .iter()
                            .zip(&seen_req)
                            .filter(|(_, s)| !**s)
                            .map(|(r, _)| {
                                (
                                    r.index,
                                    TopicKind::PerceptionRequest,
                                    format!("perception request {}", r.msg.seq),
                                )
                            }),
                    )
                    .min_by_key(|m| m.0);
                if let Some((index, topic, what)) = missing {
                    return Ok((
                        compared,
                        published,
                        Some(Divergence {
                            index: Some(index),
                            topic: rtopic(topic),
                            what: format!(
                                "the planner published {n} of the {total} recorded outputs and then not the recorded {what}"
                            ),
                            fields: Vec::new(),
                        }),
                    ));
                }
                break;
            };
            n += 1;
            compared += 1;
            match got {
                Output::Trajectory(b) => {
                    let b = *b;
                    let seq = b.seq;
                    let Some((k, a)) = rec
                        .trajectories
                        .iter()
                        .enumerate()
                        .find(|(_, t)| t.msg.seq == seq)
                    else {
                        return Ok((
                            compared,
                            published,
                            Some(Divergence {
                                index: None,
                                topic: rtopic(TopicKind::Trajectory),
                                what: format!(
                                    "output {n}: the planner published trajectory {seq}, which the recording does not have"
                                ),
                                fields: Vec::new(),
                            }),
                        ));
                    };
                    if a.msg != b {
                        return Ok((
                            compared,
                            published,
                            Some(diverge(
                                Some(a.index),
                                rtopic(TopicKind::Trajectory),
                                format!("output {n}: trajectory {seq}"),
                                &a.msg,
                                &b,
                            )),
                        ));
                    }
                    seen_traj[k] = true;
                    let Some(ack) = rec.traj_acks.iter().find(|k| k.msg.seq == seq) else {
                        continue;
                    };
                    traj_acks.send(ack.msg)?;
                    published += 1;
                    if ack.msg.accepted == 0
                        || a.msg.after().ok() == Some(AfterTrajectory::StopWhenIdle)
                    {
                        continue;
                    }
                    // The ticks up to the status that ends the planner's wait, tick by tick:
                    // the joint state, then the status.
                    let end = rec
                        .statuses
                        .iter()
                        .find(|s| s.msg.tick > boundary && ends_wait(&s.msg, seq))
                        .map_or(u64::MAX, |s| s.msg.tick);
                    let mut merged: Vec<(u64, u8, usize)> = Vec::new();
                    let mut last_tick = boundary;
                    for (i, j) in rec.joints.iter().enumerate() {
                        if j.msg.tick > last_tick && j.msg.tick <= end {
                            merged.push((j.msg.tick, 0, i));
                            last_tick = j.msg.tick;
                        }
                    }
                    for (i, s) in rec.statuses.iter().enumerate() {
                        if s.msg.tick > boundary && s.msg.tick <= end {
                            merged.push((s.msg.tick, 1, i));
                        }
                    }
                    merged.sort_by_key(|m| (m.0, m.1, m.2));
                    let mut ticks = 0usize;
                    let mut prev_tick = boundary;
                    for (tick, kind, i) in merged {
                        if kind == 0 {
                            joints.send(rec.joints[i].msg)?;
                        } else {
                            statuses.send(rec.statuses[i].msg)?;
                        }
                        published += 1;
                        if tick != prev_tick {
                            prev_tick = tick;
                            ticks += 1;
                            if ticks.is_multiple_of(TICKS_PER_MS) {
                                std::thread::sleep(Duration::from_millis(1));
                            }
                        }
                    }
                    boundary = prev_tick.max(last_tick);
                }
                Output::Request(b) => {
                    let seq = b.seq;
                    let Some((k, a)) = rec
                        .requests
                        .iter()
                        .enumerate()
                        .find(|(_, r)| r.msg.seq == seq)
                    else {
                        return Ok((
                            compared,
                            published,
                            Some(Divergence {
                                index: None,
                                topic: rtopic(TopicKind::PerceptionRequest),
                                what: format!(
                                    "output {n}: the planner published perception request {seq}, which the recording does not have"
                                ),
                                fields: Vec::new(),
                            }),
                        ));
                    };
                    // `stamp_ns` ("when it was asked") is not compared.
                    let mut a_cmp = a.msg;
                    a_cmp.stamp_ns = b.stamp_ns;
                    if a_cmp != b {
                        return Ok((
                            compared,
                            published,
                            Some(diverge(
                                Some(a.index),
                                rtopic(TopicKind::PerceptionRequest),
                                format!("output {n}: perception request {seq}"),
                                &a.msg,
                                &b,
                            )),
                        ));
                    }
                    seen_req[k] = true;
                    if let Some(o) = rec.objects.iter().find(|o| o.msg.request_seq == seq) {
                        objects.send(o.msg)?;
                        published += 1;
                    }
                    if let Some(k) = rec.perception_acks.iter().find(|k| k.msg.seq == seq) {
                        answers.send(k.msg)?;
                        published += 1;
                    }
                }
            }
        }
        Ok((compared, published, None))
    })();
    stop.request();
    let outcome = thread.join();
    let (compared, published, divergence) = result?;
    let result = match outcome {
        Ok(Ok(o)) => format!(
            "mission {}: {} pushes, {} replans, {} trajectories ({:?})",
            if o.exec.success { "succeeded" } else { "ended" },
            o.exec.pushes,
            o.exec.replans,
            o.trajectories,
            o.exec.reason
        ),
        Ok(Err(e)) => format!("the planner failed: {e}"),
        Err(_) => "the planner thread panicked".to_owned(),
    };
    Ok(PartReport {
        part: "planner",
        compared,
        published,
        divergence,
        result,
        wall_s: start.elapsed().as_secs_f64(),
    })
}

/// Reads `path` and replays the parts asked for.
///
/// # Errors
/// [`ReplayError`].
pub fn replay(
    path: &Path,
    only: Part,
    scenario_arg: Option<&str>,
) -> Result<ReplayReport, ReplayError> {
    let rec = read_recording(path)?;
    let scenario = scenario_of(path, &rec.meta, scenario_arg)?;
    let perception = if only == Part::Planner {
        None
    } else {
        Some(replay_perception(&rec, &scenario)?)
    };
    let planner = if only == Part::Perception {
        None
    } else {
        Some(replay_planner(&rec, &scenario)?)
    };
    let matched = [&perception, &planner]
        .iter()
        .all(|p| p.as_ref().is_none_or(|p| p.divergence.is_none()));
    Ok(ReplayReport {
        file: path.to_path_buf(),
        scenario: scenario.name.clone(),
        messages: rec.messages,
        counts: rec.counts.clone(),
        recorded_lost: rec.summary.as_ref().map(|s| s.lost),
        perception,
        planner,
        matched,
    })
}

/// The terminal form of a report.
#[must_use]
pub fn format_text(r: &ReplayReport) -> String {
    use std::fmt::Write as _;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "replay of {} ({}, {} messages{})",
        r.file.display(),
        r.scenario,
        r.messages,
        match r.recorded_lost {
            Some(0) => ", none lost in recording".to_owned(),
            Some(n) => format!(", WARNING: {n} lost in recording"),
            None => ", no recorder summary (cut short?)".to_owned(),
        }
    );
    for p in [&r.perception, &r.planner].into_iter().flatten() {
        let _ = writeln!(
            out,
            "{:<11} {} outputs compared, {} recorded inputs published, {:.1} s: {}",
            p.part,
            p.compared,
            p.published,
            p.wall_s,
            if p.divergence.is_none() {
                "MATCH"
            } else {
                "DIVERGED"
            }
        );
        let _ = writeln!(out, "{:<11} {}", "", p.result);
        if let Some(d) = &p.divergence {
            let _ = writeln!(
                out,
                "{:<11} first divergence: {} (recorded message {}, {})",
                "",
                d.what,
                d.index.map_or("-".to_owned(), |i| i.to_string()),
                d.topic
            );
            for f in &d.fields {
                let _ = writeln!(
                    out,
                    "{:<13} {}: recorded {}, replayed {}",
                    "", f.field, f.recorded, f.replayed
                );
            }
        }
    }
    let _ = writeln!(out, "{}", if r.matched { "MATCH" } else { "DIVERGED" });
    out
}

/// `slp replay`.
#[must_use]
pub fn run(args: &ReplayArgs) -> ExitCode {
    crate::nodes::set_quiet(true);
    match replay(&args.file, args.only, args.scenario.as_deref()) {
        Ok(r) => {
            if args.json {
                match serde_json::to_string_pretty(&r) {
                    Ok(s) => println!("{s}"),
                    Err(e) => {
                        eprintln!("slp: cannot encode the report: {e}");
                        return ExitCode::from(EXIT_FAILED);
                    }
                }
            } else {
                print!("{}", format_text(&r));
            }
            if r.matched {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(EXIT_DIVERGED)
            }
        }
        Err(e @ ReplayError::BadFile { .. }) => {
            eprintln!("slp replay: {e}");
            ExitCode::from(EXIT_BAD_FILE)
        }
        Err(e) => {
            eprintln!("slp replay: {e}");
            ExitCode::from(EXIT_FAILED)
        }
    }
}

/// The faults the recorded run injected (its perception and planner sides are replayed with
/// them: camera faults on the frames, a bad trajectory instead of the first push).
fn recorded_faults(meta: &RunMeta) -> Result<Vec<crate::faults::FaultSpec>, ReplayError> {
    meta.faults
        .iter()
        .map(|f| {
            crate::faults::FaultSpec::parse(f).map_err(|e| ReplayError::Failed {
                message: format!("the recording's fault list: {e}"),
            })
        })
        .collect()
}
