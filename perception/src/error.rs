//! The perception crate's error type.

/// What can go wrong in calibration, identification or image input.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PerceptionError {
    /// The frame's pixel buffer does not hold `width * height` bytes, or a side is zero.
    #[error("frame of {width_px} x {height_px} px has {len} bytes; expected {expected}")]
    BadFrame {
        /// Declared width.
        width_px: u32,
        /// Declared height.
        height_px: u32,
        /// Bytes present.
        len: usize,
        /// Bytes expected (`width * height`, or 1 for an empty frame).
        expected: usize,
    },
    /// The frame's size differs from the calibration's.
    #[error(
        "frame is {width_px} x {height_px} px but the calibration is for {cal_width_px} x {cal_height_px}"
    )]
    WrongSize {
        /// Frame width.
        width_px: u32,
        /// Frame height.
        height_px: u32,
        /// Calibrated width.
        cal_width_px: u32,
        /// Calibrated height.
        cal_height_px: u32,
    },
    /// An image file could not be read or decoded.
    #[error("cannot decode image {source_name}: {message}")]
    Decode {
        /// File path or description of the bytes.
        source_name: String,
        /// The decoder's message.
        message: String,
    },
    /// Not enough usable point correspondences for a map.
    #[error("{map} calibration needs at least {needed} points, got {got}")]
    TooFewPoints {
        /// `"affine"`, `"homography"` or `"projective"`.
        map: &'static str,
        /// Minimum.
        needed: usize,
        /// Given.
        got: usize,
    },
    /// The calibration points are (nearly) collinear or coplanar where they must not be.
    #[error("{map} calibration points are degenerate ({why})")]
    Degenerate {
        /// The map being fitted.
        map: &'static str,
        /// Which degeneracy.
        why: &'static str,
    },
    /// A coordinate was NaN or infinite.
    #[error("non-finite {what} in point {index}")]
    NotFinite {
        /// `"world"` or `"image"`.
        what: &'static str,
        /// 0-based index of the point.
        index: usize,
    },
    /// The pusher's marker is not in the image.
    #[error("no calibration marker found ({why})")]
    MarkerNotFound {
        /// Why the search failed.
        why: &'static str,
    },
    /// A configuration value cannot be used.
    #[error("identification config `{field}` = {value} is out of range ({why})")]
    BadConfig {
        /// Field name.
        field: &'static str,
        /// Its value.
        value: f64,
        /// Allowed range.
        why: &'static str,
    },
    /// A calibration file is malformed.
    #[error("calibration {source_name}: {message}")]
    BadCalibration {
        /// File path.
        source_name: String,
        /// What is wrong.
        message: String,
    },
    /// The boxes of the first look do not match the lab file's boxes
    /// ([`crate::Pipeline::match_at_first_look`]).
    #[error("matching the boxes seen to the lab file's: {0}")]
    NoMatch(#[from] crate::MatchError),
}

impl slp_hal::Error for PerceptionError {
    fn kind(&self) -> slp_hal::ErrorKind {
        use slp_hal::ErrorKind;
        match self {
            Self::Decode { .. } | Self::BadFrame { .. } | Self::WrongSize { .. } => {
                ErrorKind::Communication
            }
            Self::BadConfig { .. } | Self::BadCalibration { .. } => ErrorKind::Configuration,
            Self::NotFinite { .. } => ErrorKind::NotANumber,
            Self::NoMatch(e) => e.kind(),
            _ => ErrorKind::Other,
        }
    }
}
