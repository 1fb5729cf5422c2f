//! A Video4Linux2 video output device fed grey frames (feature `v4l2`): [`V4l2Output`].
//!
//! Used with the kernel's virtual test driver, vivid, whose output can loop back to its capture
//! node ([`super::loop_output_to_capture`]): a frame rendered by the simulator and written here
//! comes back through [`super::V4l2Camera`] as a lab camera's frame would
//! (`tests/vivid_loopback.rs`, run in the VM of `.ci/vm-tests.sh`).
//!
//! # Pixel formats
//! GREY when the device offers it (the frame's bytes as they are); otherwise YUYV with Y the
//! grey level and U = V = 128 (no colour).
//!
//! # Buffers
//! Memory-mapped buffers, queued and dequeued here with the V4L2 ioctls rather than through the
//! `v4l` crate's output stream: that stream starts streaming before any buffer is queued and
//! then waits for a finished buffer (`poll` for `POLLOUT`, then a `DQBUF` that on the crate's
//! non-blocking descriptor fails at once when none is done) before queueing the next. A driver
//! that starts only once several buffers are queued (vivid's output starts with two) never
//! finishes one, so that stream cannot feed it. Here each [`V4l2Output::write`] fills a buffer
//! the driver does not hold (one never queued, or one it has finished with, waited for with
//! `poll`), queues it, and starts streaming after the first.

use std::path::{Path, PathBuf};

use slp_hal::GrayFrame;
use v4l::capability::Flags as CapFlags;
use v4l::format::FieldOrder;
use v4l::v4l_sys::{
    v4l2_buf_type_V4L2_BUF_TYPE_VIDEO_OUTPUT, v4l2_buffer, v4l2_field_V4L2_FIELD_NONE,
    v4l2_memory_V4L2_MEMORY_MMAP, v4l2_requestbuffers,
};
use v4l::v4l2::vidioc::{
    VIDIOC_DQBUF, VIDIOC_QBUF, VIDIOC_QUERYBUF, VIDIOC_REQBUFS, VIDIOC_STREAMOFF, VIDIOC_STREAMON,
};
use v4l::video::Output;
use v4l::{Device, Format, FourCC};

use super::CameraError;
use super::convert::{PixelFormat, RawLayout};
use super::v4l2_raw::{device_error, ioctl, zeroed};

/// `poll(2)`'s "writing now will not block": an output buffer is done.
const POLLOUT: i16 = 0x004;

/// Buffers asked of the driver.
const BUFFERS: u32 = 3;

/// How long a write waits for the driver to finish with a buffer, by default.
const DEFAULT_TIMEOUT_MS: u32 = 2_000;

/// One memory-mapped buffer.
struct Mapping {
    ptr: *mut u8,
    len: usize,
}

/// A V4L2 video output device (`/dev/videoN` with the video output capability) that is
/// written grey frames of one size.
pub struct V4l2Output {
    device_path: PathBuf,
    device: Device,
    layout: RawLayout,
    /// Bytes of one frame in a buffer (`sizeimage`).
    frame_bytes: usize,
    buffers: Vec<Mapping>,
    /// Buffers the driver does not hold.
    free: Vec<u32>,
    streaming: bool,
    timeout_ms: u32,
}

// SAFETY: the mappings are owned by this value alone (nothing else holds their addresses), and
// the device descriptor may be used from any thread.
unsafe impl Send for V4l2Output {}

impl std::fmt::Debug for V4l2Output {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("V4l2Output")
            .field("device_path", &self.device_path)
            .field("layout", &self.layout)
            .field("buffers", &self.buffers.len())
            .field("streaming", &self.streaming)
            .finish_non_exhaustive()
    }
}

impl V4l2Output {
    /// Opens `device` (e.g. vivid's `/dev/video1`), negotiates GREY (else YUYV) at exactly
    /// `width_px` x `height_px`, progressive, and maps its buffers. Streaming starts with the
    /// first [`V4l2Output::write`].
    ///
    /// # Errors
    /// [`CameraError::Device`] naming the step: the device cannot be opened or queried, is not
    /// a streaming video output device, offers neither GREY nor YUYV, sets another size or
    /// format than asked, or refuses or cannot map the buffers.
    pub fn open(device: &Path, width_px: u32, height_px: u32) -> Result<Self, CameraError> {
        let dev_err =
            |op: &'static str| move |e: std::io::Error| device_error(device, op, e.to_string());
        let dev = Device::with_path(device).map_err(dev_err("open"))?;
        let caps = dev.query_caps().map_err(dev_err("query capabilities"))?;
        if !caps
            .capabilities
            .contains(CapFlags::VIDEO_OUTPUT | CapFlags::STREAMING)
        {
            return Err(device_error(
                device,
                "check capabilities",
                format!(
                    "not a streaming video output device ({})",
                    caps.capabilities
                ),
            ));
        }
        let offered: Vec<FourCC> = Output::enum_formats(&dev)
            .map_err(dev_err("enumerate output formats"))?
            .into_iter()
            .map(|d| d.fourcc)
            .collect();
        let Some(format) = [PixelFormat::Grey, PixelFormat::Yuyv]
            .into_iter()
            .find(|f| offered.iter().any(|o| o.repr == f.fourcc()))
        else {
            return Err(device_error(
                device,
                "choose a pixel format",
                format!(
                    "offers neither GREY nor YUYV (it offers {})",
                    offered
                        .iter()
                        .map(|f| String::from_utf8_lossy(&f.repr).into_owned())
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            ));
        };
        let mut want = Format::new(width_px, height_px, FourCC::new(&format.fourcc()));
        want.field_order = FieldOrder::Progressive;
        let got = Output::set_format(&dev, &want).map_err(dev_err("set the format"))?;
        if got.fourcc.repr != format.fourcc()
            || (got.width, got.height) != (width_px, height_px)
            || !matches!(got.field_order, FieldOrder::Progressive)
        {
            return Err(device_error(
                device,
                "set the format",
                format!(
                    "asked for {} {width_px}x{height_px} progressive; the driver set {} {}x{} {:?}",
                    format.name(),
                    String::from_utf8_lossy(&got.fourcc.repr),
                    got.width,
                    got.height,
                    got.field_order
                ),
            ));
        }
        let layout = RawLayout {
            format,
            width_px,
            height_px,
            stride_bytes: got.stride,
        };
        let packed = layout.frame_bytes()?.unwrap_or(0);
        let frame_bytes = usize::try_from(got.size).unwrap_or(usize::MAX).max(packed);
        let mut out = Self {
            device_path: device.to_owned(),
            device: dev,
            layout,
            frame_bytes,
            buffers: Vec::new(),
            free: Vec::new(),
            streaming: false,
            timeout_ms: DEFAULT_TIMEOUT_MS,
        };
        out.map_buffers()?;
        Ok(out)
    }

    fn fd(&self) -> i32 {
        self.device.handle().fd()
    }

    fn err(&self, op: &'static str, e: &std::io::Error) -> CameraError {
        device_error(&self.device_path, op, e.to_string())
    }

    fn buffer_desc(index: u32) -> v4l2_buffer {
        let mut b: v4l2_buffer = zeroed();
        b.index = index;
        b.type_ = v4l2_buf_type_V4L2_BUF_TYPE_VIDEO_OUTPUT;
        b.memory = v4l2_memory_V4L2_MEMORY_MMAP;
        b
    }

    /// Asks for [`BUFFERS`] buffers and maps each (kept in `self.buffers` as it is mapped, so
    /// that `Drop` unmaps them whatever fails later).
    fn map_buffers(&mut self) -> Result<(), CameraError> {
        let mut req: v4l2_requestbuffers = zeroed();
        req.count = BUFFERS;
        req.type_ = v4l2_buf_type_V4L2_BUF_TYPE_VIDEO_OUTPUT;
        req.memory = v4l2_memory_V4L2_MEMORY_MMAP;
        // SAFETY: VIDIOC_REQBUFS takes a `struct v4l2_requestbuffers`.
        unsafe { ioctl(self.fd(), VIDIOC_REQBUFS, &mut req) }
            .map_err(|e| self.err("request buffers", &e))?;
        if req.count == 0 {
            return Err(device_error(
                &self.device_path,
                "request buffers",
                format!("asked for {BUFFERS} memory-mapped buffers; the driver gave none"),
            ));
        }
        for index in 0..req.count {
            let mut b = Self::buffer_desc(index);
            // SAFETY: VIDIOC_QUERYBUF takes a `struct v4l2_buffer`.
            unsafe { ioctl(self.fd(), VIDIOC_QUERYBUF, &mut b) }
                .map_err(|e| self.err("query a buffer", &e))?;
            let len = b.length as usize;
            if len < self.frame_bytes {
                return Err(device_error(
                    &self.device_path,
                    "query a buffer",
                    format!(
                        "buffer {index} holds {len} bytes; a frame needs {}",
                        self.frame_bytes
                    ),
                ));
            }
            // SAFETY: for a memory-mapped buffer the driver set `m.offset` (the union's member
            // for V4L2_MEMORY_MMAP).
            let offset = unsafe { b.m.offset };
            // SAFETY: maps `len` bytes of the device at the offset the driver gave for this
            // buffer; the mapping is unmapped in `Drop` and never aliased.
            let ptr = unsafe {
                v4l::v4l2::mmap(
                    std::ptr::null_mut(),
                    len,
                    PROT_READ_WRITE,
                    MAP_SHARED,
                    self.fd(),
                    i64::from(offset),
                )
            }
            .map_err(|e| self.err("map a buffer", &e))?;
            self.buffers.push(Mapping {
                ptr: ptr.cast::<u8>(),
                len,
            });
            self.free.push(index);
        }
        // Fill the buffers in index order.
        self.free.reverse();
        Ok(())
    }

    /// How long [`V4l2Output::write`] waits for the driver to finish with a buffer.
    pub fn set_timeout_ms(&mut self, timeout_ms: u32) {
        self.timeout_ms = timeout_ms.max(1);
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

    /// Writes `frame` (of the negotiated size) into a buffer the driver does not hold and
    /// queues it; the first write starts streaming. Once every buffer is queued, waits (at most
    /// the timeout, 2 s unless [`V4l2Output::set_timeout_ms`]) for the driver to finish one.
    /// A driver may need more than one buffer queued before it shows any (vivid: two).
    ///
    /// # Errors
    /// [`CameraError::Device`] for a frame of another size than negotiated or a refused ioctl;
    /// [`CameraError::Timeout`] when the driver finished no buffer in time.
    pub fn write(&mut self, frame: &GrayFrame) -> Result<(), CameraError> {
        let (w, h) = (self.layout.width_px, self.layout.height_px);
        if (frame.width_px, frame.height_px) != (w, h)
            || frame.pixels.len() != w as usize * h as usize
        {
            return Err(device_error(
                &self.device_path,
                "write a frame",
                format!(
                    "the frame is {}x{} px with {} bytes; the output was opened for {w}x{h}",
                    frame.width_px,
                    frame.height_px,
                    frame.pixels.len()
                ),
            ));
        }
        let index = match self.free.pop() {
            Some(i) => i,
            None => self.reclaim()?,
        };
        let Some(buf) = self.buffers.get(index as usize) else {
            return Err(device_error(
                &self.device_path,
                "dequeue a buffer",
                format!(
                    "the driver returned buffer {index} of {}",
                    self.buffers.len()
                ),
            ));
        };
        // SAFETY: the mapping is `len` bytes long, live until `Drop`, and not queued (the
        // driver does not use it until the QBUF below).
        let dst = unsafe { std::slice::from_raw_parts_mut(buf.ptr, buf.len) };
        fill(&self.layout, &frame.pixels, dst)?;
        let mut b = Self::buffer_desc(index);
        b.bytesused = u32::try_from(self.frame_bytes).unwrap_or(u32::MAX);
        b.field = v4l2_field_V4L2_FIELD_NONE;
        // SAFETY: VIDIOC_QBUF takes a `struct v4l2_buffer`.
        if let Err(e) = unsafe { ioctl(self.fd(), VIDIOC_QBUF, &mut b) } {
            self.free.push(index);
            return Err(self.err("queue a buffer", &e));
        }
        if !self.streaming {
            let mut typ = v4l2_buf_type_V4L2_BUF_TYPE_VIDEO_OUTPUT;
            // SAFETY: VIDIOC_STREAMON takes the buffer type, an `int`.
            unsafe { ioctl(self.fd(), VIDIOC_STREAMON, &mut typ) }
                .map_err(|e| self.err("start streaming", &e))?;
            self.streaming = true;
        }
        Ok(())
    }

    /// Waits for the driver to finish with a buffer and takes it back.
    fn reclaim(&mut self) -> Result<u32, CameraError> {
        let wait = i32::try_from(self.timeout_ms).unwrap_or(i32::MAX);
        let ready = self
            .device
            .handle()
            .poll(POLLOUT, wait)
            .map_err(|e| self.err("wait for a buffer", &e))?;
        if ready == 0 {
            return Err(CameraError::Timeout {
                device: self.device_path.clone(),
                timeout_ms: self.timeout_ms,
            });
        }
        let mut b = Self::buffer_desc(0);
        // SAFETY: VIDIOC_DQBUF takes a `struct v4l2_buffer`.
        unsafe { ioctl(self.fd(), VIDIOC_DQBUF, &mut b) }
            .map_err(|e| self.err("dequeue a buffer", &e))?;
        Ok(b.index)
    }
}

/// `PROT_READ | PROT_WRITE` of `<sys/mman.h>`.
const PROT_READ_WRITE: i32 = 0x1 | 0x2;

/// `MAP_SHARED` of `<sys/mman.h>`.
const MAP_SHARED: i32 = 0x01;

/// Writes the grey `pixels` (packed rows of `layout`'s size) into `dst` in `layout`'s format.
fn fill(layout: &RawLayout, pixels: &[u8], dst: &mut [u8]) -> Result<(), CameraError> {
    let Some((row, stride)) = layout.row_bytes()? else {
        return Err(CameraError::BadLayout {
            format: layout.format.name(),
            width_px: layout.width_px,
            height_px: layout.height_px,
            stride_bytes: layout.stride_bytes,
            why: "an output frame must be uncompressed",
        });
    };
    let w = layout.width_px as usize;
    let h = layout.height_px as usize;
    let need = stride * (h - 1) + row;
    if dst.len() < need || pixels.len() != w * h {
        return Err(CameraError::BufferSize {
            format: layout.format.name(),
            width_px: layout.width_px,
            height_px: layout.height_px,
            len: dst.len(),
            expected: need,
        });
    }
    for (src, out) in pixels.chunks_exact(w).zip(dst.chunks_mut(stride)) {
        match layout.format {
            PixelFormat::Grey => out[..w].copy_from_slice(src),
            PixelFormat::Yuyv => {
                for (y, px) in src.iter().zip(out[..row].chunks_exact_mut(2)) {
                    px[0] = *y;
                    px[1] = 128;
                }
            }
            other => {
                return Err(CameraError::BadLayout {
                    format: other.name(),
                    width_px: layout.width_px,
                    height_px: layout.height_px,
                    stride_bytes: layout.stride_bytes,
                    why: "the output writes GREY or YUYV only",
                });
            }
        }
    }
    Ok(())
}

impl Drop for V4l2Output {
    fn drop(&mut self) {
        if self.streaming {
            let mut typ = v4l2_buf_type_V4L2_BUF_TYPE_VIDEO_OUTPUT;
            // SAFETY: VIDIOC_STREAMOFF takes the buffer type, an `int`. A failure leaves the
            // driver streaming until the descriptor closes below, which stops it.
            let _ = unsafe { ioctl(self.fd(), VIDIOC_STREAMOFF, &mut typ) };
        }
        for m in self.buffers.drain(..) {
            // SAFETY: each mapping was made by `mmap` with this length and is unmapped once.
            // A failure can only mean a bad address, which these are not; the descriptor's
            // close releases the buffers either way.
            let _ = unsafe { v4l::v4l2::munmap(m.ptr.cast(), m.len) };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grey_is_copied_row_by_row_into_a_padded_stride() {
        let layout = RawLayout {
            format: PixelFormat::Grey,
            width_px: 3,
            height_px: 2,
            stride_bytes: 4,
        };
        let mut dst = [9u8; 8];
        fill(&layout, &[1, 2, 3, 4, 5, 6], &mut dst).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(dst, [1, 2, 3, 9, 4, 5, 6, 9]);
    }

    #[test]
    fn yuyv_carries_the_grey_in_y_and_no_colour() {
        let layout = RawLayout::packed(PixelFormat::Yuyv, 2, 2);
        let mut dst = [0u8; 8];
        fill(&layout, &[10, 20, 30, 40], &mut dst).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(dst, [10, 128, 20, 128, 30, 128, 40, 128]);
        // The capture side's conversion reads the same grey back.
        let mut back = GrayFrame::default();
        super::super::to_grey(&layout, &dst, &mut back).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(back.pixels, [10, 20, 30, 40]);
    }

    #[test]
    fn a_short_buffer_or_frame_is_an_error_not_a_panic() {
        let layout = RawLayout::packed(PixelFormat::Grey, 4, 4);
        let mut dst = [0u8; 15];
        let e = fill(&layout, &[0; 16], &mut dst).err();
        assert!(
            matches!(e, Some(CameraError::BufferSize { expected: 16, .. })),
            "{e:?}"
        );
        let mut dst = [0u8; 16];
        assert!(fill(&layout, &[0; 15], &mut dst).is_err());
    }
}
