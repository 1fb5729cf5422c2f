//! Cameras for the lab: the pixel formats webcams deliver converted to grey ([`convert`]), a
//! camera that plays a folder of image files in name order ([`FolderCamera`], for replaying the lab's
//! saved frames at a desk) and, behind the cargo feature `v4l2`, a Video4Linux2 capture device
//! (`V4l2Camera`, e.g. the lab's overhead camera on `/dev/video0`), a Video4Linux2 output device
//! written grey frames (`V4l2Output`) and the setup that loops the kernel's vivid test driver's
//! output back to its capture node (`loop_output_to_capture`), so that rendered frames reach
//! perception through the same capture code a lab camera's do.
//!
//! Every camera here implements [`slp_hal::Camera`] like the simulated one, so the perception
//! node runs unchanged on any of them.
//!
//! # What has been tried
//! The conversions are tested on sample buffers built in the tests (hand-encoded YUYV, JPEGs
//! encoded in the test, truncated and random buffers); the folder camera on folders the tests
//! write and through the camera conformance suite and the perception node (root `tests/`).
//! **The V4L2 path has not been tried on a physical camera.** On the kernel's vivid test driver,
//! in the VM of `.ci/vm-tests.sh`, the capture side passes the camera conformance suite and feeds
//! the perception node (root `tests/camera_conformance.rs`, `tests/camera_node.rs`), and the
//! output writer and the vivid loop carry a rendered frame back to it unchanged
//! (`tests/vivid_loopback.rs`, GREY on both sides); the output's YUYV path is tested on buffers
//! only, and only the format vivid negotiates has been captured from a device.

pub mod convert;
mod folder;
#[cfg(feature = "v4l2")]
mod v4l2;
#[cfg(feature = "v4l2")]
mod v4l2_output;
#[cfg(feature = "v4l2")]
mod v4l2_raw;
#[cfg(feature = "v4l2")]
mod vivid;

use std::path::PathBuf;

use slp_hal::ErrorKind;

pub use convert::{PixelFormat, RawLayout, to_grey};
pub use folder::{AtEnd, FolderCamera, FolderConfig};
#[cfg(feature = "v4l2")]
pub use v4l2::{V4l2Camera, V4l2Config, frame_stamp_ns};
#[cfg(feature = "v4l2")]
pub use v4l2_output::V4l2Output;
#[cfg(feature = "v4l2")]
pub use vivid::{VividLoop, loop_output_to_capture};

/// What can go wrong converting a camera buffer, playing a folder or talking to a V4L2 device.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum CameraError {
    /// The frame layout cannot describe an image: a zero side, a row stride shorter than a row,
    /// or more bytes than the machine can address.
    #[error("{format} frame of {width_px} x {height_px} px, stride {stride_bytes} B: {why}")]
    BadLayout {
        /// The pixel format's name.
        format: &'static str,
        /// Declared width.
        width_px: u32,
        /// Declared height.
        height_px: u32,
        /// Declared bytes per row (0: packed rows).
        stride_bytes: u32,
        /// What is wrong.
        why: &'static str,
    },
    /// An uncompressed buffer does not hold exactly `stride * height` bytes (a truncated frame,
    /// or a frame of another size or format than negotiated).
    #[error("{format} frame of {width_px} x {height_px} px has {len} bytes; expected {expected}")]
    BufferSize {
        /// The pixel format's name.
        format: &'static str,
        /// Declared width.
        width_px: u32,
        /// Declared height.
        height_px: u32,
        /// Bytes present.
        len: usize,
        /// Bytes expected.
        expected: usize,
    },
    /// A compressed (MJPEG) frame is not a complete JPEG image.
    #[error("MJPEG frame of {len} bytes does not decode: {message}")]
    Jpeg {
        /// Bytes present.
        len: usize,
        /// The decoder's (or the structure check's) message.
        message: String,
    },
    /// A compressed frame decoded to another size than negotiated.
    #[error(
        "MJPEG frame is {width_px} x {height_px} px; expected {expected_width_px} x {expected_height_px}"
    )]
    JpegSize {
        /// Decoded width.
        width_px: u32,
        /// Decoded height.
        height_px: u32,
        /// Negotiated width.
        expected_width_px: u32,
        /// Negotiated height.
        expected_height_px: u32,
    },
    /// The folder cannot be listed.
    #[error("cannot read the folder {}: {message}", dir.display())]
    FolderUnreadable {
        /// The folder.
        dir: PathBuf,
        /// The operating system's message.
        message: String,
    },
    /// The folder holds no `.png`, `.jpg` or `.jpeg` file.
    #[error("the folder {} holds no .png, .jpg or .jpeg file", dir.display())]
    EmptyFolder {
        /// The folder.
        dir: PathBuf,
    },
    /// An image file cannot be read or decoded.
    #[error("cannot read image {}: {message}", path.display())]
    File {
        /// The file.
        path: PathBuf,
        /// The reader's or decoder's message.
        message: String,
    },
    /// An image file has another size than the folder's first file.
    #[error("image {} is {width_px} x {height_px} px; the folder's first image is {expected_width_px} x {expected_height_px}", path.display())]
    SizeChanged {
        /// The file.
        path: PathBuf,
        /// Its width.
        width_px: u32,
        /// Its height.
        height_px: u32,
        /// The first file's width.
        expected_width_px: u32,
        /// The first file's height.
        expected_height_px: u32,
    },
    /// Every file of the folder was played and the camera does not loop.
    #[error("played all {played} images of {} (the folder camera does not loop)", dir.display())]
    EndOfFolder {
        /// The folder.
        dir: PathBuf,
        /// Files played.
        played: usize,
    },
    /// A V4L2 call failed.
    #[error("{} {op}: {message}", device.display())]
    Device {
        /// The device node.
        device: PathBuf,
        /// What was being done.
        op: &'static str,
        /// The operating system's message.
        message: String,
    },
    /// The device offers no pixel format this module converts.
    #[error("{} offers none of GREY, YUYV, UYVY, MJPG, RGB3, BGR3 (it offers {offered})", device.display())]
    NoFormat {
        /// The device node.
        device: PathBuf,
        /// The formats it offers, as FourCC codes.
        offered: String,
    },
    /// No frame arrived within the configured timeout.
    #[error("{} delivered no frame within {timeout_ms} ms", device.display())]
    Timeout {
        /// The device node.
        device: PathBuf,
        /// The timeout.
        timeout_ms: u32,
    },
    /// Frames came, but none exposed at or after the stamp asked for within the wait asked for.
    #[error(
        "{} delivered no frame exposed at or after {not_before_ns} ns within {waited_ms} ms (newest: {newest_ns:?} ns)",
        device.display()
    )]
    NoFrameAfter {
        /// The device node.
        device: PathBuf,
        /// The earliest exposure asked for, ns on the device's clock.
        not_before_ns: u64,
        /// How long it waited, ms.
        waited_ms: u64,
        /// The newest exposure delivered, ns.
        newest_ns: Option<u64>,
    },
    /// The driver flagged a frame as corrupted.
    #[error("{} flagged frame {sequence} as corrupted", device.display())]
    CorruptFrame {
        /// The device node.
        device: PathBuf,
        /// The driver's frame sequence number.
        sequence: u32,
    },
}

impl slp_hal::Error for CameraError {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::BadLayout { .. }
            | Self::FolderUnreadable { .. }
            | Self::EmptyFolder { .. }
            | Self::NoFormat { .. } => ErrorKind::Configuration,
            Self::BufferSize { .. }
            | Self::Jpeg { .. }
            | Self::JpegSize { .. }
            | Self::File { .. }
            | Self::SizeChanged { .. }
            | Self::Device { .. }
            | Self::CorruptFrame { .. } => ErrorKind::Communication,
            Self::EndOfFolder { .. } => ErrorKind::InvalidState,
            Self::Timeout { .. } | Self::NoFrameAfter { .. } => ErrorKind::Timeout,
        }
    }
}
