//! A Video4Linux2 capture device as a [`Camera`], through the `v4l` crate (feature `v4l2`).
//!
//! **Not tried on a physical camera.** CI runs the camera conformance suite on it against the
//! kernel's virtual test driver, vivid, in a VM (`.ci/vm-tests.sh`); elsewhere the suite reports
//! its instance as skipped. The conversion of each pixel format it may negotiate
//! ([`super::convert`]) is tested on buffers built in the tests; on a device, only the format
//! vivid negotiates has run.
//!
//! # Clock
//! Frames carry the driver's buffer timestamp, `CLOCK_MONOTONIC` for UVC webcams and `vivid`
//! (the clock of [`slp_hal::MonotonicClock`]), so [`Camera::capture_after`] compares them with
//! stamps of the arm's real-time clock. A driver stamp ahead of that clock when the frame is
//! dequeued is taken as the dequeue time ([`frame_stamp_ns`]; counted by
//! [`V4l2Camera::stamps_ahead`]).
//!
//! # Building
//! `v4l` generates its kernel-header bindings at build time with bindgen, which loads libclang:
//! the feature needs a libclang shared library and the kernel's `linux/videodev2.h` (Debian:
//! `apt-get install libclang-dev linux-libc-dev`). That is why the feature is off by default.
//!
//! # Panics
//! The `v4l` crate itself panics on a few malformed driver answers (a non-UTF-8 card name, an
//! unknown field order); its stream panics in `Drop` when stopping fails, which this driver
//! avoids by stopping the stream itself and leaking it, not panicking, when that fails.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use slp_hal::{Camera, CameraInfo, GrayFrame, MonotonicClock, TimestampNs};
use v4l::buffer::Type;
use v4l::capability::Flags as CapFlags;
use v4l::io::mmap::Stream;
use v4l::io::traits::{CaptureStream, Stream as _};
use v4l::video::Capture;
use v4l::{Device, Format, FourCC};

use super::CameraError;
use super::convert::{PixelFormat, RawLayout, to_grey};

/// How a [`V4l2Camera`] is opened.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct V4l2Config {
    /// Width asked for; the driver may choose the nearest size it has ([`Camera::info`] tells).
    pub width_px: u32,
    /// Height asked for.
    pub height_px: u32,
    /// Memory-mapped buffers in the driver's queue (at least 2).
    pub buffers: u32,
    /// How long a capture waits for a frame.
    pub timeout_ms: u32,
    /// Frames dropped before the first one delivered, while auto exposure settles.
    pub warmup_frames: u32,
}

impl Default for V4l2Config {
    /// 640 x 480, 4 buffers, 2 s timeout, 5 warm-up frames.
    fn default() -> Self {
        Self {
            width_px: 640,
            height_px: 480,
            buffers: 4,
            timeout_ms: 2_000,
            warmup_frames: 5,
        }
    }
}

/// A V4L2 capture device (`/dev/videoN`) delivering grey frames.
///
/// Opening negotiates the first pixel format of [`PixelFormat::PREFERENCE`] the device offers
/// (GREY, then YUYV, UYVY, MJPEG, RGB24, BGR24) at the asked size, and streams with
/// memory-mapped buffers. Each capture dequeues the next filled buffer and converts it; frames
/// are stamped with the driver's buffer timestamp (the kernel's monotonic clock for UVC
/// webcams).
pub struct V4l2Camera {
    device_path: PathBuf,
    stream: Option<Stream<'static>>,
    _device: Device,
    layout: RawLayout,
    warmup_left: u32,
    timeout_ms: u32,
    stamps_ahead: u64,
    /// The last dequeue timed out: every buffer is queued, none is held.
    requeued_unread: bool,
    /// Streaming has started (the first capture starts it).
    streaming: bool,
    /// How long the next dequeue may wait for a frame.
    wait: Duration,
}

/// `poll(2)`'s "there is data to read": a capture buffer is done.
const POLLIN: i16 = 0x001;

/// A frame's stamp from the driver's buffer timestamp (`sec`, `usec` on `CLOCK_MONOTONIC`) and
/// the monotonic clock when it was dequeued, and whether the driver's stamp was ahead of that
/// clock. A frame cannot have been exposed after it was delivered: a stamp ahead of the clock
/// (a driver on another clock, or one that stamps the schedule of its frames rather than their
/// exposure) is taken as the dequeue time, so that a stale frame never passes for one exposed
/// later than it was. A negative timestamp is 0.
#[must_use]
pub fn frame_stamp_ns(sec: i64, usec: i64, now_ns: TimestampNs) -> (TimestampNs, bool) {
    let sec = u64::try_from(sec).unwrap_or(0);
    let usec = u64::try_from(usec).unwrap_or(0);
    let device = sec
        .saturating_mul(1_000_000_000)
        .saturating_add(usec.saturating_mul(1_000));
    if device > now_ns {
        (now_ns, true)
    } else {
        (device, false)
    }
}

impl std::fmt::Debug for V4l2Camera {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("V4l2Camera")
            .field("device_path", &self.device_path)
            .field("layout", &self.layout)
            .finish_non_exhaustive()
    }
}

impl V4l2Camera {
    /// Opens `device` (e.g. `/dev/video0`), negotiates a format and maps the buffers. Streaming
    /// starts with the first capture.
    ///
    /// # Errors
    /// [`CameraError::Device`] when the device cannot be opened or queried, is not a streaming
    /// capture device, or refuses the buffers; [`CameraError::NoFormat`] when it offers no
    /// format this crate converts; [`CameraError::BadLayout`] for a negotiated layout that cannot
    /// be an image.
    pub fn open(device: &Path, cfg: &V4l2Config) -> Result<Self, CameraError> {
        let dev_err = |op: &'static str| {
            move |e: std::io::Error| CameraError::Device {
                device: device.to_owned(),
                op,
                message: e.to_string(),
            }
        };
        let dev = Device::with_path(device).map_err(dev_err("open"))?;
        let caps = dev.query_caps().map_err(dev_err("query capabilities"))?;
        if !caps
            .capabilities
            .contains(CapFlags::VIDEO_CAPTURE | CapFlags::STREAMING)
        {
            return Err(CameraError::Device {
                device: device.to_owned(),
                op: "check capabilities",
                message: format!(
                    "not a streaming video capture device ({})",
                    caps.capabilities
                ),
            });
        }
        let offered: Vec<FourCC> = dev
            .enum_formats()
            .map_err(dev_err("enumerate formats"))?
            .into_iter()
            .map(|d| d.fourcc)
            .collect();
        let mut layout = None;
        'formats: for want in PixelFormat::PREFERENCE {
            for &fourcc in &offered {
                if PixelFormat::from_fourcc(fourcc.repr) != Some(want) {
                    continue;
                }
                let mut fmt = Format::new(cfg.width_px, cfg.height_px, fourcc);
                fmt.field_order = v4l::format::FieldOrder::Progressive;
                let got = dev.set_format(&fmt).map_err(dev_err("set format"))?;
                if PixelFormat::from_fourcc(got.fourcc.repr) == Some(want) {
                    layout = Some(RawLayout {
                        format: want,
                        width_px: got.width,
                        height_px: got.height,
                        stride_bytes: got.stride,
                    });
                    break 'formats;
                }
            }
        }
        let Some(layout) = layout else {
            return Err(CameraError::NoFormat {
                device: device.to_owned(),
                offered: offered
                    .iter()
                    .map(|f| String::from_utf8_lossy(&f.repr).into_owned())
                    .collect::<Vec<_>>()
                    .join(", "),
            });
        };
        layout.row_bytes()?;
        let mut stream = Stream::with_buffers(&dev, Type::VideoCapture, cfg.buffers.max(2))
            .map_err(dev_err("map buffers"))?;
        stream.set_timeout(Duration::from_millis(u64::from(
            cfg.timeout_ms.clamp(1, i32::MAX as u32),
        )));
        Ok(Self {
            device_path: device.to_owned(),
            stream: Some(stream),
            _device: dev,
            layout,
            warmup_left: cfg.warmup_frames,
            timeout_ms: cfg.timeout_ms,
            stamps_ahead: 0,
            requeued_unread: false,
            streaming: false,
            wait: Duration::from_millis(u64::from(cfg.timeout_ms.max(1))),
        })
    }

    /// Frames whose driver stamp was ahead of the monotonic clock when they were dequeued (each
    /// stamped with the dequeue time instead). Nonzero means the device's clock is not
    /// `CLOCK_MONOTONIC`, or runs ahead of it.
    #[must_use]
    pub fn stamps_ahead(&self) -> u64 {
        self.stamps_ahead
    }

    /// The negotiated format, size and stride.
    #[must_use]
    pub fn layout(&self) -> RawLayout {
        self.layout
    }

    /// The device node.
    #[must_use]
    pub fn device_path(&self) -> &Path {
        &self.device_path
    }

    fn next_frame(&mut self, frame: &mut GrayFrame) -> Result<(), CameraError> {
        let device = &self.device_path;
        let Some(stream) = self.stream.as_mut() else {
            return Err(CameraError::Device {
                device: device.clone(),
                op: "capture",
                message: "the stream was stopped".to_owned(),
            });
        };
        // `next` queues the buffer it handed out last, then dequeues one. After a dequeue that
        // timed out inside it, that buffer is queued already and queueing it again fails
        // (EINVAL): take one buffer back first (the oldest frame, dropped unread), which `next`
        // then queues. Once streaming, the wait for a frame is a `poll` of our own before
        // `next`, so that a wait that times out leaves the stream as it was: each capture then
        // needs one new frame within its wait, whatever the frame interval.
        let wait_ms = i32::try_from(self.wait.as_millis())
            .unwrap_or(i32::MAX)
            .max(1);
        let timeout = || CameraError::Timeout {
            device: device.clone(),
            timeout_ms: u32::try_from(wait_ms).unwrap_or(u32::MAX),
        };
        let dequeue_err = |e: std::io::Error| CameraError::Device {
            device: device.clone(),
            op: "dequeue a buffer",
            message: e.to_string(),
        };
        stream.set_timeout(self.wait);
        if self.requeued_unread {
            match CaptureStream::dequeue(stream) {
                Ok(_) => self.requeued_unread = false,
                Err(e) if e.kind() == std::io::ErrorKind::TimedOut => return Err(timeout()),
                Err(e) => return Err(dequeue_err(e)),
            }
        }
        if self.streaming && stream.handle().poll(POLLIN, wait_ms).map_err(dequeue_err)? == 0 {
            return Err(timeout());
        }
        self.streaming = true;
        let got = CaptureStream::next(stream);
        self.requeued_unread = matches!(&got, Err(e) if e.kind() == std::io::ErrorKind::TimedOut);
        let (buf, meta) = got.map_err(|e| {
            if e.kind() == std::io::ErrorKind::TimedOut {
                timeout()
            } else {
                dequeue_err(e)
            }
        })?;
        if meta.flags.contains(v4l::buffer::Flags::ERROR) {
            return Err(CameraError::CorruptFrame {
                device: device.clone(),
                sequence: meta.sequence,
            });
        }
        // `bytesused` is the payload; 0 (some drivers for uncompressed formats) means all of it.
        let used = match meta.bytesused as usize {
            0 => buf.len(),
            n => n.min(buf.len()),
        };
        let mut data = &buf[..used];
        // Drivers may pad an uncompressed payload past `stride * height` (`sizeimage`).
        if let Some(n) = self.layout.frame_bytes()?
            && data.len() > n
        {
            data = &data[..n];
        }
        to_grey(&self.layout, data, frame)?;
        let ts = meta.timestamp;
        let (stamp_ns, ahead) = frame_stamp_ns(ts.sec, ts.usec, MonotonicClock::read_ns());
        frame.stamp_ns = stamp_ns;
        self.stamps_ahead += u64::from(ahead);
        Ok(())
    }
}

impl Camera for V4l2Camera {
    type Error = CameraError;

    fn info(&self) -> CameraInfo {
        CameraInfo {
            width_px: self.layout.width_px,
            height_px: self.layout.height_px,
        }
    }

    /// Dequeues the next frame (the first capture starts streaming and drops the warm-up
    /// frames) and converts it to grey.
    ///
    /// # Errors
    /// [`CameraError::Timeout`] when no frame arrives in time, [`CameraError::CorruptFrame`]
    /// when the driver flags one, [`CameraError::Device`] when dequeuing fails, and the
    /// conversion's errors ([`to_grey`]) for a short or undecodable buffer.
    fn capture(&mut self, frame: &mut GrayFrame) -> Result<(), Self::Error> {
        while self.warmup_left > 0 {
            self.warmup_left -= 1;
            match self.next_frame(frame) {
                Ok(()) | Err(CameraError::CorruptFrame { .. } | CameraError::Jpeg { .. }) => {}
                Err(e) => return Err(e),
            }
        }
        self.next_frame(frame)
    }

    /// Dequeues frames until one exposed at or after `not_before_ns` (`CLOCK_MONOTONIC`), each
    /// dequeue waiting at most what is left of `timeout` (and at most the configured
    /// [`V4l2Config::timeout_ms`]); older frames are dropped.
    ///
    /// # Errors
    /// [`CameraError::NoFrameAfter`] when only older frames came within `timeout`,
    /// [`CameraError::Timeout`] when the device delivered none; otherwise as
    /// [`V4l2Camera::capture`].
    fn capture_after(
        &mut self,
        not_before_ns: TimestampNs,
        timeout: Duration,
        frame: &mut GrayFrame,
    ) -> Result<(), Self::Error> {
        let start = Instant::now();
        let device_wait = Duration::from_millis(u64::from(self.timeout_ms.max(1)));
        loop {
            let left = timeout.saturating_sub(start.elapsed());
            self.wait = left.clamp(Duration::from_millis(1), device_wait);
            let got = self.capture(frame);
            self.wait = device_wait;
            got?;
            if frame.stamp_ns >= not_before_ns {
                return Ok(());
            }
            let waited = start.elapsed();
            if waited >= timeout {
                return Err(CameraError::NoFrameAfter {
                    device: self.device_path.clone(),
                    not_before_ns,
                    waited_ms: u64::try_from(waited.as_millis()).unwrap_or(u64::MAX),
                    newest_ns: Some(frame.stamp_ns),
                });
            }
        }
    }
}

impl Drop for V4l2Camera {
    fn drop(&mut self) {
        if let Some(mut stream) = self.stream.take()
            && stream.stop().is_err()
        {
            // `v4l`'s stream panics in its own `Drop` when stopping fails; leak it instead.
            std::mem::forget(stream);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::frame_stamp_ns;

    #[test]
    fn a_driver_stamp_at_or_before_the_dequeue_is_kept() {
        assert_eq!(
            frame_stamp_ns(12, 345_678, 13_000_000_000),
            (12_345_678_000, false)
        );
        assert_eq!(
            frame_stamp_ns(12, 345_678, 12_345_678_000),
            (12_345_678_000, false)
        );
    }

    #[test]
    fn a_driver_stamp_ahead_of_the_dequeue_is_the_dequeue_time() {
        assert_eq!(
            frame_stamp_ns(57, 169_307, 56_900_000_000),
            (56_900_000_000, true)
        );
    }

    #[test]
    fn a_negative_driver_stamp_is_zero() {
        assert_eq!(frame_stamp_ns(-1, -5, 10), (0, false));
    }
}
