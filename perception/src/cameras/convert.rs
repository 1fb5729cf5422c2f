//! Camera buffers to grey frames: the pixel formats webcams and machine-vision cameras deliver.
//!
//! - `GREY` (8-bit luma, also called Y8 / Y800): copied.
//! - `YUYV` and `UYVY` (YUV 4:2:2, two bytes per pixel): the Y samples are taken, chroma dropped.
//! - `RGB3` / `BGR3` (24-bit RGB, BGR): luma with the ITU-R BT.601 weights
//!   `Y = 0.299 R + 0.587 G + 0.114 B` (in 16.16 fixed point, rounded).
//! - `MJPG` (Motion JPEG: one JPEG image per frame): decoded with the `image` crate's JPEG
//!   decoder; colour frames are turned to grey with the same BT.601 weights, so the result is the
//!   JPEG's own Y channel up to rounding. Frames without Huffman tables (common in webcam MJPEG,
//!   which relies on the standard tables of ITU T.81 Annex K) are decoded with those tables, and a
//!   frame must end with the EOI marker (trailing zero padding allowed): a truncated frame is an
//!   error, not a half-grey image.
//!
//! Every function validates the buffer against the layout and returns a [`CameraError`]; none
//! panics on outside bytes.

use slp_hal::GrayFrame;

use super::CameraError;

/// A pixel format this module converts to grey.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum PixelFormat {
    /// 8-bit grey (V4L2 `GREY`).
    Grey,
    /// YUV 4:2:2 as Y0 U Y1 V (V4L2 `YUYV`).
    Yuyv,
    /// YUV 4:2:2 as U Y0 V Y1 (V4L2 `UYVY`).
    Uyvy,
    /// 24-bit R G B (V4L2 `RGB3`).
    Rgb24,
    /// 24-bit B G R (V4L2 `BGR3`).
    Bgr24,
    /// Motion JPEG: each frame a JPEG image (V4L2 `MJPG`, also `JPEG`).
    Mjpeg,
}

impl PixelFormat {
    /// Every format, in the order a capture device's formats are preferred: uncompressed grey,
    /// then 4:2:2 (cheap to convert), then MJPEG (webcams' only format at high resolutions), then
    /// 24-bit RGB.
    pub const PREFERENCE: [Self; 6] = [
        Self::Grey,
        Self::Yuyv,
        Self::Uyvy,
        Self::Mjpeg,
        Self::Rgb24,
        Self::Bgr24,
    ];

    /// The V4L2 FourCC code.
    #[must_use]
    pub const fn fourcc(self) -> [u8; 4] {
        match self {
            Self::Grey => *b"GREY",
            Self::Yuyv => *b"YUYV",
            Self::Uyvy => *b"UYVY",
            Self::Rgb24 => *b"RGB3",
            Self::Bgr24 => *b"BGR3",
            Self::Mjpeg => *b"MJPG",
        }
    }

    /// The format of a FourCC code (`GREY`, `Y800`, `YUYV`, `YUY2`, `UYVY`, `RGB3`, `BGR3`,
    /// `MJPG`, `JPEG`), or `None`.
    #[must_use]
    pub fn from_fourcc(code: [u8; 4]) -> Option<Self> {
        match &code {
            b"GREY" | b"Y800" | b"Y8  " => Some(Self::Grey),
            b"YUYV" | b"YUY2" => Some(Self::Yuyv),
            b"UYVY" => Some(Self::Uyvy),
            b"RGB3" => Some(Self::Rgb24),
            b"BGR3" => Some(Self::Bgr24),
            b"MJPG" | b"JPEG" => Some(Self::Mjpeg),
            _ => None,
        }
    }

    /// Bytes per pixel of an uncompressed format; `None` for MJPEG.
    #[must_use]
    pub const fn bytes_per_pixel(self) -> Option<u32> {
        match self {
            Self::Grey => Some(1),
            Self::Yuyv | Self::Uyvy => Some(2),
            Self::Rgb24 | Self::Bgr24 => Some(3),
            Self::Mjpeg => None,
        }
    }

    /// A short name (the FourCC code).
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            Self::Grey => "GREY",
            Self::Yuyv => "YUYV",
            Self::Uyvy => "UYVY",
            Self::Rgb24 => "RGB3",
            Self::Bgr24 => "BGR3",
            Self::Mjpeg => "MJPG",
        }
    }
}

/// How a buffer holds a frame: format, size and row stride.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RawLayout {
    /// Pixel format.
    pub format: PixelFormat,
    /// Width in pixels.
    pub width_px: u32,
    /// Height in pixels.
    pub height_px: u32,
    /// Bytes from one row's start to the next (V4L2 `bytesperline`); 0 for packed rows. Ignored
    /// for MJPEG.
    pub stride_bytes: u32,
}

impl RawLayout {
    /// A layout with packed rows (no padding).
    #[must_use]
    pub const fn packed(format: PixelFormat, width_px: u32, height_px: u32) -> Self {
        Self {
            format,
            width_px,
            height_px,
            stride_bytes: 0,
        }
    }

    /// Bytes of one row of pixels (without padding) and from row to row; `None` for MJPEG.
    ///
    /// # Errors
    /// [`CameraError::BadLayout`] for a zero side, a stride shorter than a row, or a frame larger
    /// than `usize` can count.
    pub fn row_bytes(&self) -> Result<Option<(usize, usize)>, CameraError> {
        let bad = |why| CameraError::BadLayout {
            format: self.format.name(),
            width_px: self.width_px,
            height_px: self.height_px,
            stride_bytes: self.stride_bytes,
            why,
        };
        if self.width_px == 0 || self.height_px == 0 {
            return Err(bad("a side is zero"));
        }
        let Some(bpp) = self.format.bytes_per_pixel() else {
            return Ok(None);
        };
        let row = usize::try_from(u64::from(self.width_px) * u64::from(bpp))
            .map_err(|_| bad("too large"))?;
        let stride = match self.stride_bytes {
            0 => row,
            s => usize::try_from(s).map_err(|_| bad("too large"))?,
        };
        if stride < row {
            return Err(bad("the stride is shorter than a row of pixels"));
        }
        stride
            .checked_mul(self.height_px as usize)
            .ok_or_else(|| bad("too large"))?;
        Ok(Some((row, stride)))
    }

    /// Bytes an uncompressed frame occupies (`stride * height`); `None` for MJPEG.
    ///
    /// # Errors
    /// As [`RawLayout::row_bytes`].
    pub fn frame_bytes(&self) -> Result<Option<usize>, CameraError> {
        Ok(self
            .row_bytes()?
            .map(|(_, stride)| stride * self.height_px as usize))
    }
}

/// ITU-R BT.601 luma of an 8-bit RGB pixel, rounded: `0.299 R + 0.587 G + 0.114 B` in 16.16
/// fixed point (weights 19595, 38470, 7471, summing to 65536 so white stays 255).
#[must_use]
pub const fn bt601_luma(r: u8, g: u8, b: u8) -> u8 {
    let y = 19_595 * r as u32 + 38_470 * g as u32 + 7_471 * b as u32 + 32_768;
    (y >> 16) as u8
}

/// Converts one camera buffer to a grey frame: sets `frame`'s size and pixels (its buffer is
/// reused), not its stamp.
///
/// # Errors
/// [`CameraError::BadLayout`] for a layout that cannot describe an image;
/// [`CameraError::BufferSize`] when an uncompressed buffer is not exactly `stride * height`
/// bytes; [`CameraError::Jpeg`] for an MJPEG frame that is not a complete JPEG image;
/// [`CameraError::JpegSize`] when it decodes to another size than the layout's. On error `frame`
/// is left as it was.
///
/// # Real-time
/// Uncompressed formats allocate only when `frame`'s buffer must grow; MJPEG allocates the
/// decoded image.
pub fn to_grey(layout: &RawLayout, data: &[u8], frame: &mut GrayFrame) -> Result<(), CameraError> {
    let Some((row, stride)) = layout.row_bytes()? else {
        return mjpeg_to_grey(layout, data, frame);
    };
    let expected = stride * layout.height_px as usize;
    if data.len() != expected {
        return Err(CameraError::BufferSize {
            format: layout.format.name(),
            width_px: layout.width_px,
            height_px: layout.height_px,
            len: data.len(),
            expected,
        });
    }
    let w = layout.width_px as usize;
    frame.width_px = layout.width_px;
    frame.height_px = layout.height_px;
    frame.pixels.clear();
    frame.pixels.reserve(w * layout.height_px as usize);
    for line in data.chunks_exact(stride) {
        let line = &line[..row];
        match layout.format {
            PixelFormat::Grey => frame.pixels.extend_from_slice(line),
            PixelFormat::Yuyv => frame.pixels.extend(line.iter().step_by(2)),
            PixelFormat::Uyvy => frame.pixels.extend(line.iter().skip(1).step_by(2)),
            PixelFormat::Rgb24 => frame
                .pixels
                .extend(line.chunks_exact(3).map(|p| bt601_luma(p[0], p[1], p[2]))),
            PixelFormat::Bgr24 => frame
                .pixels
                .extend(line.chunks_exact(3).map(|p| bt601_luma(p[2], p[1], p[0]))),
            PixelFormat::Mjpeg => {}
        }
    }
    Ok(())
}

fn mjpeg_to_grey(
    layout: &RawLayout,
    data: &[u8],
    frame: &mut GrayFrame,
) -> Result<(), CameraError> {
    let jpeg_err = |message: String| CameraError::Jpeg {
        len: data.len(),
        message,
    };
    let structure = check_jpeg(data).map_err(|m| jpeg_err(m.to_owned()))?;
    let patched;
    let bytes = if structure.has_huffman_tables {
        data
    } else {
        patched = with_default_huffman_tables(data);
        &patched
    };
    let img = image::load_from_memory_with_format(bytes, image::ImageFormat::Jpeg)
        .map_err(|e| jpeg_err(e.to_string()))?;
    let (w, h) = (img.width(), img.height());
    if (w, h) != (layout.width_px, layout.height_px) {
        return Err(CameraError::JpegSize {
            width_px: w,
            height_px: h,
            expected_width_px: layout.width_px,
            expected_height_px: layout.height_px,
        });
    }
    frame.width_px = w;
    frame.height_px = h;
    frame.pixels.clear();
    match img {
        image::DynamicImage::ImageLuma8(g) => frame.pixels.extend_from_slice(g.as_raw()),
        other => frame.pixels.extend(
            other
                .to_rgb8()
                .as_raw()
                .chunks_exact(3)
                .map(|p| bt601_luma(p[0], p[1], p[2])),
        ),
    }
    Ok(())
}

/// What [`check_jpeg`] found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct JpegStructure {
    /// A DHT segment precedes the first scan.
    pub has_huffman_tables: bool,
}

/// Walks a JPEG's marker segments up to the first scan and checks that the data ends with EOI
/// (after any zero padding, which UVC cameras leave in MJPEG buffers). Decoders fill a truncated
/// scan with zeros and "succeed"; this catches the truncation first.
pub(crate) fn check_jpeg(data: &[u8]) -> Result<JpegStructure, &'static str> {
    if data.len() < 4 || data[0] != 0xFF || data[1] != 0xD8 {
        return Err("no JPEG start-of-image marker");
    }
    let mut p = 2;
    let mut has_huffman_tables = false;
    loop {
        if p >= data.len() || data[p] != 0xFF {
            return Err("malformed marker segment before the first scan");
        }
        while p < data.len() && data[p] == 0xFF {
            p += 1;
        }
        let Some(&marker) = data.get(p) else {
            return Err("data ends inside the headers");
        };
        p += 1;
        match marker {
            // Standalone markers: TEM, RSTn.
            0x01 | 0xD0..=0xD7 => continue,
            0xD8 | 0xD9 | 0x00 => return Err("unexpected marker before the first scan"),
            _ => {}
        }
        let Some(len) = data
            .get(p..p + 2)
            .map(|b| usize::from(u16::from_be_bytes([b[0], b[1]])))
        else {
            return Err("data ends inside the headers");
        };
        if len < 2 || p + len > data.len() {
            return Err("a header segment runs past the end of the data");
        }
        if marker == 0xC4 {
            has_huffman_tables = true;
        }
        p += len;
        if marker == 0xDA {
            break;
        }
    }
    let end = data.iter().rposition(|&b| b != 0).map_or(0, |i| i + 1);
    if end < p + 2 || data[end - 2] != 0xFF || data[end - 1] != 0xD9 {
        return Err("no end-of-image marker: the frame is truncated");
    }
    Ok(JpegStructure { has_huffman_tables })
}

/// The JPEG with an `AVI1` APP0 segment after SOI: the tag Motion-JPEG AVI files (and UVC
/// webcams) mark frames with, telling the decoder to use the standard Huffman tables of ITU T.81
/// Annex K.3 for those the frame does not define.
fn with_default_huffman_tables(data: &[u8]) -> Vec<u8> {
    const APP0_AVI1: [u8; 9] = [0xFF, 0xE0, 0x00, 0x07, b'A', b'V', b'I', b'1', 0x00];
    let mut out = Vec::with_capacity(data.len() + APP0_AVI1.len());
    out.extend_from_slice(&data[..2]);
    out.extend_from_slice(&APP0_AVI1);
    out.extend_from_slice(&data[2..]);
    out
}
