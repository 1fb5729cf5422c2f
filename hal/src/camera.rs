//! The overhead camera. Declared here; the simulated camera and the perception pipeline that
//! consumes it arrive with the perception issue.

use crate::{Error, TimestampNs};

/// What a camera produces.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CameraInfo {
    /// Image width in pixels.
    pub width_px: u32,
    /// Image height in pixels.
    pub height_px: u32,
}

/// One grey (8-bit) image, row major, `width_px * height_px` bytes.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct GrayFrame {
    /// Width in pixels.
    pub width_px: u32,
    /// Height in pixels.
    pub height_px: u32,
    /// When the image was exposed, on the backend's clock.
    pub stamp_ns: TimestampNs,
    /// Pixels, row major.
    pub pixels: Vec<u8>,
}

/// A camera that delivers grey images.
pub trait Camera: Send {
    /// The backend's error type.
    type Error: Error;

    /// Resolution of the frames [`Camera::capture`] delivers.
    fn info(&self) -> CameraInfo;

    /// Captures one frame into `frame`, reusing its buffer.
    ///
    /// # Errors
    /// When the device cannot deliver an image (kind `Timeout`, `Communication`, `DeviceFault`).
    fn capture(&mut self, frame: &mut GrayFrame) -> Result<(), Self::Error>;
}
