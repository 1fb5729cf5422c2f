//! The overhead camera: what a frame is and the [`Camera`] trait every camera implements (the
//! simulator's renderer, the simulated scene over iceoryx2, a folder of files, a V4L2 device, and
//! wrappers that inject faults), so the perception node runs on any of them.
//!
//! # Clocks
//! A frame's `stamp_ns` is when it was exposed, on the camera's clock: simulated time for the
//! simulator, the kernel's monotonic clock for a V4L2 device, a virtual clock for a folder of
//! files. [`Camera::capture_after`] compares stamps on that clock; its timeout is a real-time wait.

use std::time::Duration;

use crate::{Error, ErrorKind, TimestampNs};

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
    /// When the image was exposed, on the camera's clock.
    pub stamp_ns: TimestampNs,
    /// Pixels, row major.
    pub pixels: Vec<u8>,
}

impl GrayFrame {
    /// Makes this frame a copy of `other`, reusing its pixel buffer (a derived `clone_from`
    /// would allocate a new one).
    pub fn copy_from(&mut self, other: &GrayFrame) {
        self.width_px = other.width_px;
        self.height_px = other.height_px;
        self.stamp_ns = other.stamp_ns;
        self.pixels.clear();
        self.pixels.extend_from_slice(&other.pixels);
    }
}

/// A camera that delivers grey images.
///
/// Errors say what went wrong through [`Error::kind`], which generic code (the perception node)
/// acts on:
/// - [`ErrorKind::Timeout`]: no frame exposed late enough arrived in time; asking again may
///   succeed.
/// - [`ErrorKind::Configuration`]: there is no usable camera (none configured, a spec that
///   cannot be used); asking again will not help.
/// - [`ErrorKind::Communication`], [`ErrorKind::DeviceFault`], [`ErrorKind::InvalidState`]:
///   the device or the link to it failed, or the camera cannot deliver in its state (a folder
///   played to its end).
pub trait Camera: Send {
    /// The camera's error type.
    type Error: Error;

    /// Resolution of the frames the camera delivers.
    fn info(&self) -> CameraInfo;

    /// Captures the camera's next frame into `frame`, reusing its buffer.
    ///
    /// # Errors
    /// When the device cannot deliver an image (kind `Timeout`, `Communication`, `DeviceFault`,
    /// `InvalidState`).
    fn capture(&mut self, frame: &mut GrayFrame) -> Result<(), Self::Error>;

    /// Captures a frame exposed at or after `not_before_ns` (the camera's clock) into `frame`,
    /// reusing its buffer, waiting at most about `timeout` for it. Frames exposed earlier are
    /// passed over. There is no default: only the camera knows whether it can wait, for how
    /// long, and how to say that nothing came.
    ///
    /// # Errors
    /// Kind [`ErrorKind::Timeout`] when no such frame arrived within `timeout` (a camera that
    /// knows none can arrive says so at once); otherwise as [`Camera::capture`]. On an error
    /// `frame`'s content is unspecified.
    ///
    /// # Real-time
    /// Blocks up to `timeout` (a device's own capture timeout may add to it, see the
    /// implementation); not for a hard real-time thread.
    fn capture_after(
        &mut self,
        not_before_ns: TimestampNs,
        timeout: Duration,
        frame: &mut GrayFrame,
    ) -> Result<(), Self::Error>;
}

impl<C: Camera + ?Sized> Camera for &mut C {
    type Error = C::Error;

    fn info(&self) -> CameraInfo {
        (**self).info()
    }

    fn capture(&mut self, frame: &mut GrayFrame) -> Result<(), Self::Error> {
        (**self).capture(frame)
    }

    fn capture_after(
        &mut self,
        not_before_ns: TimestampNs,
        timeout: Duration,
        frame: &mut GrayFrame,
    ) -> Result<(), Self::Error> {
        (**self).capture_after(not_before_ns, timeout, frame)
    }
}

/// The error of [`NoCamera`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("no camera is configured")]
pub struct NoCameraError;

impl Error for NoCameraError {
    /// [`ErrorKind::Configuration`]: asking again will not help.
    fn kind(&self) -> ErrorKind {
        ErrorKind::Configuration
    }
}

/// The camera of a setup that has none: every capture fails with [`NoCameraError`] at once.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct NoCamera;

impl Camera for NoCamera {
    type Error = NoCameraError;

    /// A zero-sized image.
    fn info(&self) -> CameraInfo {
        CameraInfo {
            width_px: 0,
            height_px: 0,
        }
    }

    fn capture(&mut self, _: &mut GrayFrame) -> Result<(), Self::Error> {
        Err(NoCameraError)
    }

    fn capture_after(
        &mut self,
        _: TimestampNs,
        _: Duration,
        _: &mut GrayFrame,
    ) -> Result<(), Self::Error> {
        Err(NoCameraError)
    }
}
