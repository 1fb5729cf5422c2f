//! The perception node: today it only holds its ports. The perception pipeline (calibration,
//! identification, tracking) is being built in `slp-perception` under its own issue, and the
//! simulated camera renders from the simulator's world, which the control node owns; so there is
//! nothing real to publish yet, and this node says so instead of publishing invented boxes.
//! Requests ("observe now") are received and logged as unanswered.

use std::time::Duration;

use super::{NodeError, log};
use crate::ipc::messages::{ObjectListMsg, PerceptionRequestMsg};
use crate::ipc::{Names, Shutdown, TopicKind, create_node, open_topic};

/// What the perception node did.
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct PerceptionOutcome {
    /// Requests received (none answered yet).
    pub requests: u64,
}

/// Runs the perception node until `shutdown`.
///
/// # Errors
/// [`NodeError`] when the services cannot be set up.
pub fn run_perception(names: &Names, shutdown: &Shutdown) -> Result<PerceptionOutcome, NodeError> {
    let node = create_node(names, "perception")?;
    let requests = open_topic::<PerceptionRequestMsg>(&node, names, TopicKind::PerceptionRequest)?
        .subscriber_builder()
        .buffer_size(TopicKind::PerceptionRequest.qos().buffer)
        .create()
        .map_err(|e| NodeError::port("subscriber", names, TopicKind::PerceptionRequest, &e))?;
    // Held so peers find the service and its publisher; nothing is sent on it yet.
    let _objects = open_topic::<ObjectListMsg>(&node, names, TopicKind::Objects)?
        .publisher_builder()
        .create()
        .map_err(|e| NodeError::port("publisher", names, TopicKind::Objects, &e))?;
    log(
        "perception",
        &format!(
            "up on slp/{}: ports only (the camera and the pipeline exist in `slp perceive` but are not wired into this node yet); no object lists or frames are published, requests are logged unanswered",
            names.instance()
        ),
    );
    let mut outcome = PerceptionOutcome::default();
    while !shutdown.is_requested() {
        while let Ok(Some(r)) = requests.receive() {
            outcome.requests += 1;
            log(
                "perception",
                &format!(
                    "request {} not answered: no perception pipeline yet",
                    r.payload().seq
                ),
            );
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    Ok(outcome)
}
