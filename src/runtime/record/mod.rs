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
//! Files: `taps.rs` holds the subscriptions, one per topic; `mcap_file.rs` the schemas, the
//! channels and the writer thread, and the checks and copies of whole files; `recorder.rs` the
//! recorder's threads and its loop; [`wire`] the payloads' recorded form.
//!
//! [`FrameHeaderMsg`]: crate::runtime::ipc::messages::FrameHeaderMsg

pub mod wire;

mod mcap_file;
mod recorder;
mod taps;

use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use serde::{Deserialize, Serialize};
use slp_sim::scenario::Scenario;

use crate::runtime::ipc::{IpcError, Names, TopicKind};

pub use mcap_file::{check_integrity, rewrite, schema_of};
pub use recorder::{Recorder, start};
pub use taps::{open_frames, open_topic_with_buffer, record_buffer};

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
    /// The stack's configuration of the run (`--config`), replayed with it; `None` in a
    /// recording made before runs had one: the defaults.
    #[serde(default)]
    pub config: Option<crate::runtime::config::StackConfig>,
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

/// The wall clock, ns since the Unix epoch.
fn now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
}

/// The run's description for `scenario` under `names`, with the stack's `config`.
#[must_use]
pub fn run_meta(
    names: &Names,
    scenario: &Scenario,
    spec: &RecordSpec,
    seed: u64,
    peer_timeout: Duration,
    faults: &[crate::runtime::faults::FaultSpec],
    config: &crate::runtime::config::StackConfig,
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
        config: Some(config.clone()),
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

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;

    use super::taps::GapCheck;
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
