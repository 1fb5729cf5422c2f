//! The crate's one error type.

use slp_hal::ErrorKind;

/// What was wrong with a model query or an update. `Copy`, no `String`: cheap on any path.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PlannerError {
    /// An input was NaN or infinite.
    #[error("{what} is not finite")]
    NotFinite {
        /// Which input.
        what: &'static str,
    },
    /// A box (or contact patch) with zero or negative length or width.
    #[error("degenerate box: {length_m} m x {width_m} m (both must be positive)")]
    DegenerateBox {
        /// Length along body x, metres.
        length_m: f64,
        /// Width along body y, metres.
        width_m: f64,
    },
    /// A push that moves the pusher by nothing (zero speed or zero duration).
    #[error("zero-length push: speed {speed_m_s} m/s for {duration_s} s")]
    ZeroLengthPush {
        /// Pusher speed, m/s.
        speed_m_s: f64,
        /// Push duration, s.
        duration_s: f64,
    },
    /// The push point lies beyond the end of the pushed edge.
    #[error("offset {offset_m} m lies beyond the edge (half length {half_edge_m} m)")]
    OffsetBeyondEdge {
        /// The requested offset from the edge's midpoint, metres.
        offset_m: f64,
        /// Half the edge's length, metres.
        half_edge_m: f64,
    },
    /// A model parameter out of its domain (friction, load, damping, weight, noise).
    #[error("parameter {name} = {value} is out of range ({expected})")]
    BadParameter {
        /// The parameter.
        name: &'static str,
        /// Its value.
        value: f64,
        /// What it must be.
        expected: &'static str,
    },
    /// The pusher does not move into the pushed face, so it cannot push.
    #[error("the pusher moves away from the face (normal speed {normal_speed_m_s} m/s)")]
    NotPushing {
        /// Pusher velocity component along the face's inward normal, m/s.
        normal_speed_m_s: f64,
    },
    /// An update the estimator cannot use (e.g. eq. (10) divides by a vanishing term).
    #[error("ill-conditioned update: {what}")]
    IllConditioned {
        /// Why.
        what: &'static str,
    },
    /// A numerical solve failed to bracket or converge.
    #[error("no solution: {what}")]
    NoSolution {
        /// Which solve.
        what: &'static str,
    },
    /// A combination the code does not offer (e.g. an estimator a model does not run).
    #[error("unsupported: {what}")]
    Unsupported {
        /// What was asked for.
        what: &'static str,
    },
}

impl slp_hal::Error for PlannerError {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::NotFinite { .. } => ErrorKind::NotANumber,
            Self::DegenerateBox { .. }
            | Self::ZeroLengthPush { .. }
            | Self::OffsetBeyondEdge { .. }
            | Self::BadParameter { .. }
            | Self::Unsupported { .. } => ErrorKind::Configuration,
            _ => ErrorKind::Other,
        }
    }
}

/// `Ok(v)` when `v` is finite, else [`PlannerError::NotFinite`].
pub(crate) fn finite(v: f64, what: &'static str) -> Result<f64, PlannerError> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(PlannerError::NotFinite { what })
    }
}

/// `Ok(v)` when `v` is finite and positive: [`PlannerError::NotFinite`], else
/// [`PlannerError::BadParameter`] (`expected: "> 0"`).
pub(crate) fn positive(v: f64, name: &'static str) -> Result<f64, PlannerError> {
    finite(v, name)?;
    if v <= 0.0 {
        return Err(PlannerError::BadParameter {
            name,
            value: v,
            expected: "> 0",
        });
    }
    Ok(v)
}
