//! The benchmarks' error.

/// Why a benchmark failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum BenchError {
    /// iceoryx2 refused something.
    #[error("iceoryx2: {what}: {message}")]
    Iceoryx2 {
        /// What was being done.
        what: String,
        /// iceoryx2's error.
        message: String,
    },
    /// A benchmark could not be set up (its arguments, the scenario, the simulator, the
    /// control node) or stopped early.
    #[error("setup: {message}")]
    Setup {
        /// What failed.
        message: String,
    },
    /// The peer (thread or process) failed or did not appear.
    #[error("peer: {message}")]
    Peer {
        /// What happened.
        message: String,
    },
}

/// A [`BenchError::Setup`] saying `e`.
pub(super) fn setup_err(e: &dyn std::fmt::Display) -> BenchError {
    BenchError::Setup {
        message: e.to_string(),
    }
}

/// A [`BenchError::Peer`] saying `e`.
pub(super) fn peer_err(e: &dyn std::fmt::Display) -> BenchError {
    BenchError::Peer {
        message: e.to_string(),
    }
}
