//! Image files and camera buffers come from outside. The first byte picks the path:
//! - even: `decode_image` (PNG or JPEG by content, as `slp perceive --from-image` and the folder
//!   camera read files): an image or a `PerceptionError`, never a panic; an image has as many
//!   pixels as its sides say.
//! - odd: `cameras::to_grey` with a layout from the next bytes (format, width, height, stride)
//!   and the rest as the buffer: on success the frame has the layout's size, GREY and YUYV/UYVY
//!   copy the right bytes; on error the frame is left as it was.
#![no_main]

use libfuzzer_sys::fuzz_target;
use slp_hal::GrayFrame;
use slp_perception::cameras::{PixelFormat, RawLayout, to_grey};
use slp_perception::decode_image;

fuzz_target!(|data: &[u8]| {
    let Some((&mode, rest)) = data.split_first() else {
        return;
    };
    if mode % 2 == 0 {
        if let Ok(img) = decode_image(rest, "fuzz") {
            assert_eq!(
                img.as_raw().len() as u64,
                u64::from(img.width()) * u64::from(img.height())
            );
        }
        return;
    }
    if rest.len() < 5 {
        return;
    }
    let format = PixelFormat::PREFERENCE[usize::from(rest[0]) % PixelFormat::PREFERENCE.len()];
    // Small sides (1..=64 px, 0 now and then) so buffers of the right size are reachable.
    let side = |b: u8| u32::from(b % 65);
    let stride_bytes = match rest[3] {
        0..=127 => 0,
        s => u32::from(s - 128),
    };
    let layout = RawLayout {
        format,
        width_px: side(rest[1]),
        height_px: side(rest[2]),
        stride_bytes,
    };
    let buf = &rest[4..];
    let sentinel = GrayFrame {
        width_px: 7,
        height_px: 3,
        stamp_ns: 11,
        pixels: vec![5; 21],
    };
    let mut frame = sentinel.clone();
    match to_grey(&layout, buf, &mut frame) {
        Ok(()) => {
            assert_eq!(
                (frame.width_px, frame.height_px),
                (layout.width_px, layout.height_px)
            );
            let (w, h) = (layout.width_px as usize, layout.height_px as usize);
            assert_eq!(frame.pixels.len(), w * h);
            assert_eq!(
                frame.stamp_ns, sentinel.stamp_ns,
                "to_grey must not touch the stamp"
            );
            let stride = if stride_bytes == 0 {
                w * format.bytes_per_pixel().unwrap_or(0) as usize
            } else {
                stride_bytes as usize
            };
            for y in 0..h {
                for x in 0..w {
                    let expected = match format {
                        PixelFormat::Grey => buf[y * stride + x],
                        PixelFormat::Yuyv => buf[y * stride + 2 * x],
                        PixelFormat::Uyvy => buf[y * stride + 2 * x + 1],
                        _ => continue,
                    };
                    assert_eq!(frame.pixels[y * w + x], expected, "pixel ({x}, {y})");
                }
            }
        }
        Err(e) => {
            assert!(!e.to_string().is_empty());
            assert_eq!(frame, sentinel, "a failed conversion changed the frame");
        }
    }
});
