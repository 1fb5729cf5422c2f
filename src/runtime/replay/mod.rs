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
//! The command line (`slp replay`: arguments, terminal report, exit statuses) is
//! `crate::cli::replay`.
//!
//! Files: `recording.rs` reads and checks the recording, `peers.rs` holds the replayer's
//! ports, `perception.rs` and `planner.rs` replay the two parts, `report.rs` is the comparison's
//! vocabulary (divergences and reports).

mod peers;
mod perception;
mod planner;
mod recording;
mod report;

use std::path::{Path, PathBuf};

use serde::Serialize;

pub use perception::replay_perception;
pub use planner::replay_planner;
pub use recording::{Frame, Rec, Recording, read_recording, recording_from_bytes, scenario_of};
pub use report::{Divergence, FieldDiff, PartReport, ReplayReport};

use crate::runtime::ipc::IpcError;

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
