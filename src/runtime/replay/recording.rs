//! Reading a recording and checking it: the MCAP file decoded into the messages the replayed
//! peers need, the scenario rebuilt and compared with the recorded one, the recorded faults.

use std::collections::BTreeMap;
use std::path::Path;

use slp_sim::scenario::Scenario;

use super::ReplayError;
use crate::runtime::ipc::TopicKind;
use crate::runtime::ipc::messages::TrajectoryAckMsg;
use crate::runtime::ipc::messages::{
    ControlStatusMsg, FrameHeaderMsg, JointStateMsg, ObjectListMsg, PerceptionAckMsg,
    PerceptionRequestMsg, SimSceneMsg, TrajectoryMsg,
};
use crate::runtime::record::wire::Wire;
use crate::runtime::record::{RUN_TOPIC, RecordSummary, RunMeta};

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

impl Recording {
    /// No messages yet, and a placeholder description until the recorded one is read.
    fn empty() -> Self {
        Self {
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
                config: None,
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
        }
    }

    /// The service name of `topic` in the recorded instance.
    pub(super) fn topic(&self, topic: TopicKind) -> String {
        format!("slp/{}/{}", self.meta.instance, topic.path())
    }

    /// Files message `index` of `topic` (`sub`: its path below the instance) under its kind;
    /// a topic the replay does not use is skipped.
    fn push(
        &mut self,
        path: &Path,
        index: usize,
        topic: &str,
        sub: &str,
        d: &[u8],
    ) -> Result<(), ReplayError> {
        match sub {
            p if p == TopicKind::Trajectory.path() => {
                self.trajectories.push(decode(path, index, topic, d)?);
            }
            p if p == TopicKind::PerceptionRequest.path() => {
                self.requests.push(decode(path, index, topic, d)?);
            }
            p if p == TopicKind::TrajectoryAck.path() => {
                self.traj_acks.push(decode(path, index, topic, d)?);
            }
            p if p == TopicKind::JointState.path() => {
                self.joints.push(decode(path, index, topic, d)?);
            }
            p if p == TopicKind::ControlStatus.path() => {
                self.statuses.push(decode(path, index, topic, d)?);
            }
            p if p == TopicKind::Objects.path() => {
                self.objects.push(decode(path, index, topic, d)?);
            }
            p if p == TopicKind::PerceptionAck.path() => {
                self.perception_acks.push(decode(path, index, topic, d)?);
            }
            p if p == TopicKind::SimScene.path() => {
                self.scenes.push(decode(path, index, topic, d)?);
            }
            p if p == TopicKind::CameraFrame.path() => {
                self.frames.push(decode_frame(path, index, topic, d)?);
            }
            _ => {}
        }
        Ok(())
    }
}

pub(super) fn bad(path: &Path, message: impl Into<String>) -> ReplayError {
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

/// Message `index` of `topic` as a camera frame (header, then exactly its pixels).
fn decode_frame(
    path: &Path,
    index: usize,
    topic: &str,
    d: &[u8],
) -> Result<Rec<Frame>, ReplayError> {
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
    Ok(Rec {
        index,
        msg: (h, pixels.to_vec()),
    })
}

/// Message `index`, the first on [`RUN_TOPIC`], as the run's description of a format this slp
/// reads.
fn decode_meta(path: &Path, index: usize, data: &[u8]) -> Result<RunMeta, ReplayError> {
    let v: RunMeta = serde_json::from_slice(data).map_err(|e| {
        bad(
            path,
            format!("message {index} on {RUN_TOPIC}: not a run description: {e}"),
        )
    })?;
    if v.format != crate::runtime::record::FORMAT {
        return Err(bad(
            path,
            format!(
                "recording format {}, this slp reads {}",
                v.format,
                crate::runtime::record::FORMAT
            ),
        ));
    }
    Ok(v)
}

/// Reads and decodes a recording.
///
/// # Errors
/// [`ReplayError::BadFile`] for an unreadable, truncated or corrupted file, a file that is not
/// MCAP, or an MCAP file that is not an slp recording.
pub fn read_recording(path: &Path) -> Result<Recording, ReplayError> {
    let bytes = std::fs::read(path).map_err(|e| bad(path, format!("cannot read: {e}")))?;
    recording_from_bytes(&bytes, path)
}

/// Decodes a recording from the bytes of its file; `path` names it in errors. What
/// [`read_recording`] does once the file is read (and what the fuzz target feeds).
///
/// # Errors
/// [`ReplayError::BadFile`] for truncated or corrupted bytes, bytes that are not MCAP, or MCAP
/// that is not an slp recording.
pub fn recording_from_bytes(bytes: &[u8], path: &Path) -> Result<Recording, ReplayError> {
    const MAGIC: &[u8] = b"\x89MCAP0\r\n";
    if !bytes.starts_with(MAGIC) {
        return Err(bad(path, "not an MCAP file (no MCAP magic at the start)"));
    }
    crate::runtime::record::check_integrity(bytes)
        .map_err(|e| bad(path, format!("MCAP: {e} (truncated or corrupted)")))?;
    let stream =
        mcap::MessageStream::new_with_options(bytes, mcap::read::Options::ValidateChunkCrcs.into())
            .map_err(|e| bad(path, format!("MCAP: {e}")))?;
    let mut meta: Option<RunMeta> = None;
    let mut summary = None;
    let mut prefix = String::new();
    let mut rec = Recording::empty();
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
                let v = decode_meta(path, index, &m.data)?;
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
        rec.push(path, index, topic, sub, &m.data)?;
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

/// The faults the recorded run injected (its perception and planner sides are replayed with
/// them: camera faults on the frames, a bad trajectory instead of the first push).
pub(super) fn recorded_faults(
    meta: &RunMeta,
) -> Result<Vec<crate::runtime::faults::FaultSpec>, ReplayError> {
    meta.faults
        .iter()
        .map(|f| {
            crate::runtime::faults::FaultSpec::parse(f).map_err(|e| ReplayError::Failed {
                message: format!("the recording's fault list: {e}"),
            })
        })
        .collect()
}

/// The peers' timeout of the recorded run, within 1 s to 10 min.
pub(super) fn peer_timeout(meta: &RunMeta) -> std::time::Duration {
    std::time::Duration::from_secs_f64(meta.peer_timeout_s.clamp(1.0, 600.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The fuzz target `mcap_read`'s seed: the first messages of each topic of a one-box
    /// `slp run --record`, with the run's description and summary (after the target's mode
    /// byte).
    fn seed() -> Vec<u8> {
        let p = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/fuzz/corpus/mcap_read/one-box-file"
        );
        let mut b = std::fs::read(p).unwrap();
        assert_eq!(b.remove(0), 0, "the seed's mode byte picks the file form");
        b
    }

    #[test]
    fn the_fuzz_seed_is_a_recording() {
        let r = recording_from_bytes(&seed(), Path::new("seed.mcap")).unwrap();
        assert_eq!(r.meta.format, crate::runtime::record::FORMAT);
        assert_eq!(r.meta.scenario_name, "one-box");
        assert!(r.summary.is_some(), "the recorder's summary is kept");
        assert_eq!((r.joints.len(), r.statuses.len()), (2, 2));
        assert_eq!(r.frames.len(), 1);
        assert!(!r.trajectories.is_empty() && !r.objects.is_empty());
    }

    #[test]
    fn garbage_bytes_get_an_error_naming_the_file_and_the_problem() {
        let good = seed();
        let mut flipped = good.clone();
        flipped[good.len() / 2] ^= 0x40;
        let magic = b"\x89MCAP0\r\n".to_vec();
        let cases: [(&[u8], &str); 5] = [
            (b"", "not an MCAP file"),
            (b"PNG and other things", "not an MCAP file"),
            (&magic, "truncated or corrupted"),
            (&good[..good.len() / 2], "truncated or corrupted"),
            (&flipped, "truncated or corrupted"),
        ];
        for (bytes, says) in cases {
            let e = recording_from_bytes(bytes, Path::new("x.mcap")).unwrap_err();
            let msg = e.to_string();
            assert!(matches!(e, ReplayError::BadFile { .. }), "{msg}");
            assert!(msg.starts_with("x.mcap: ") && msg.contains(says), "{msg}");
        }
    }
}
