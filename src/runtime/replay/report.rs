//! The comparison's vocabulary: what a replayed part reports, and its first divergence from the
//! recording with the fields that differ.

use std::collections::BTreeMap;
use std::path::PathBuf;

use serde::Serialize;

use crate::runtime::record::wire::{self, Wire};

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

impl Divergence {
    /// A divergence without field differences (a message missing on one side, pixels).
    pub(super) fn at(index: Option<usize>, topic: String, what: String) -> Self {
        Self {
            index,
            topic,
            what,
            fields: Vec::new(),
        }
    }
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

/// Outputs compared and recorded inputs published so far in a part's replay.
#[derive(Debug, Default, Clone, Copy)]
pub(super) struct Tally {
    pub(super) compared: u64,
    pub(super) published: u64,
}

/// The divergence of a replayed `got` from the recorded `rec`, with (up to 20 of) the fields
/// that differ.
pub(super) fn diverge<T: Wire>(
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
