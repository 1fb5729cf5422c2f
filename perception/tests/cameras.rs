//! The lab's cameras without a device: every pixel conversion on sample buffers built here
//! (hand-encoded YUYV and UYVY, RGB and BGR, JPEGs encoded here, as webcams send them with and
//! without Huffman tables), garbage buffers refused; the folder camera on folders written here;
//! `decode_image` reading JPEG by content.
#![allow(missing_docs, clippy::unwrap_used)]

use std::path::{Path, PathBuf};

use image::codecs::jpeg::JpegEncoder;
use slp_hal::{Camera, Error as _, ErrorKind, GrayFrame};
use slp_perception::cameras::convert::bt601_luma;
use slp_perception::cameras::{
    AtEnd, CameraError, FolderCamera, FolderConfig, PixelFormat, RawLayout, to_grey,
};
use slp_perception::{PerceptionError, decode_image};

const W: u32 = 64;
const H: u32 = 48;

/// A smooth colour test picture: R, G, B ramps in different directions.
fn rgb_source() -> image::RgbImage {
    image::RgbImage::from_fn(W, H, |x, y| {
        image::Rgb([
            (x * 255 / (W - 1)) as u8,
            (y * 255 / (H - 1)) as u8,
            (255 - (x + y) * 255 / (W + H - 2)) as u8,
        ])
    })
}

fn bt601_of(img: &image::RgbImage) -> Vec<u8> {
    img.pixels().map(|p| bt601_luma(p[0], p[1], p[2])).collect()
}

/// A grey ramp: pixel (x, y) is 3x + 2y.
fn grey_ramp(x: u32, y: u32) -> u8 {
    (3 * x + 2 * y) as u8
}

fn jpeg(img: &image::RgbImage, quality: u8) -> Vec<u8> {
    let mut out = Vec::new();
    JpegEncoder::new_with_quality(&mut out, quality)
        .encode_image(img)
        .unwrap();
    out
}

/// The JPEG without its DHT segments (as many webcams' MJPEG frames come).
fn strip_huffman_tables(data: &[u8]) -> Vec<u8> {
    let mut out = data[..2].to_vec();
    let mut p = 2;
    loop {
        let marker = data[p + 1];
        let len = usize::from(u16::from_be_bytes([data[p + 2], data[p + 3]]));
        if marker != 0xC4 {
            out.extend_from_slice(&data[p..p + 2 + len]);
        }
        p += 2 + len;
        if marker == 0xDA {
            break;
        }
    }
    out.extend_from_slice(&data[p..]);
    out
}

fn deterministic_bytes(n: usize, mut seed: u64) -> Vec<u8> {
    (0..n)
        .map(|_| {
            seed = seed
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (seed >> 56) as u8
        })
        .collect()
}

fn mean_max_abs(a: &[u8], b: &[u8]) -> (f64, u8) {
    assert_eq!(a.len(), b.len());
    let d: Vec<u8> = a.iter().zip(b).map(|(x, y)| x.abs_diff(*y)).collect();
    let mean = d.iter().map(|&v| f64::from(v)).sum::<f64>() / d.len() as f64;
    (mean, d.into_iter().max().unwrap_or(0))
}

#[test]
fn yuyv_and_uyvy_give_the_y_samples() {
    // Encode the ramp by hand: 4:2:2, two pixels share one U and one V (arbitrary chroma, which
    // must not leak into the grey).
    let mut yuyv = Vec::new();
    let mut uyvy = Vec::new();
    for y in 0..H {
        for x in (0..W).step_by(2) {
            let (y0, y1) = (grey_ramp(x, y), grey_ramp(x + 1, y));
            let (u, v) = ((x * 7 + y) as u8, (200 - x) as u8);
            yuyv.extend_from_slice(&[y0, u, y1, v]);
            uyvy.extend_from_slice(&[u, y0, v, y1]);
        }
    }
    let want: Vec<u8> = (0..H)
        .flat_map(|y| (0..W).map(move |x| grey_ramp(x, y)))
        .collect();
    let mut f = GrayFrame::default();
    to_grey(&RawLayout::packed(PixelFormat::Yuyv, W, H), &yuyv, &mut f).unwrap();
    assert_eq!((f.width_px, f.height_px), (W, H));
    assert_eq!(f.pixels, want);
    let mut g = GrayFrame::default();
    to_grey(&RawLayout::packed(PixelFormat::Uyvy, W, H), &uyvy, &mut g).unwrap();
    assert_eq!(g.pixels, want);
}

#[test]
fn grey_passes_through_and_row_padding_is_skipped() {
    let stride = W + 13;
    let mut buf = Vec::new();
    for y in 0..H {
        buf.extend((0..W).map(|x| grey_ramp(x, y)));
        buf.extend(std::iter::repeat_n(0xEE, (stride - W) as usize));
    }
    let layout = RawLayout {
        format: PixelFormat::Grey,
        width_px: W,
        height_px: H,
        stride_bytes: stride,
    };
    let mut f = GrayFrame::default();
    to_grey(&layout, &buf, &mut f).unwrap();
    let want: Vec<u8> = (0..H)
        .flat_map(|y| (0..W).map(move |x| grey_ramp(x, y)))
        .collect();
    assert_eq!(f.pixels, want);
    // Padded YUYV too.
    let mut yuyv = Vec::new();
    for y in 0..H {
        for x in 0..W {
            yuyv.extend_from_slice(&[grey_ramp(x, y), 128]);
        }
        yuyv.extend_from_slice(&[1, 2, 3, 4]);
    }
    let layout = RawLayout {
        format: PixelFormat::Yuyv,
        width_px: W,
        height_px: H,
        stride_bytes: 2 * W + 4,
    };
    to_grey(&layout, &yuyv, &mut f).unwrap();
    assert_eq!(f.pixels[(H * W - 1) as usize], grey_ramp(W - 1, H - 1));
}

#[test]
fn rgb_and_bgr_use_bt601_weights() {
    // Primaries against the float weights 0.299, 0.587, 0.114.
    for (rgb, y) in [
        ([255u8, 0, 0], 0.299 * 255.0),
        ([0, 255, 0], 0.587 * 255.0),
        ([0, 0, 255], 0.114 * 255.0),
        ([255, 255, 255], 255.0),
        ([0, 0, 0], 0.0),
        ([40, 120, 200], 0.299 * 40.0 + 0.587 * 120.0 + 0.114 * 200.0),
    ] {
        let got = f64::from(bt601_luma(rgb[0], rgb[1], rgb[2]));
        assert!((got - y).abs() <= 0.5, "{rgb:?}: {got} vs {y}");
    }
    let src = rgb_source();
    let rgb = src.as_raw().clone();
    let bgr: Vec<u8> = rgb
        .chunks_exact(3)
        .flat_map(|p| [p[2], p[1], p[0]])
        .collect();
    let want = bt601_of(&src);
    let mut f = GrayFrame::default();
    to_grey(&RawLayout::packed(PixelFormat::Rgb24, W, H), &rgb, &mut f).unwrap();
    assert_eq!(f.pixels, want);
    to_grey(&RawLayout::packed(PixelFormat::Bgr24, W, H), &bgr, &mut f).unwrap();
    assert_eq!(f.pixels, want);
}

#[test]
fn mjpeg_decodes_to_bt601_luma_with_and_without_huffman_tables() {
    let src = rgb_source();
    let want = bt601_of(&src);
    let data = jpeg(&src, 95);
    let layout = RawLayout::packed(PixelFormat::Mjpeg, W, H);
    let mut f = GrayFrame::default();
    to_grey(&layout, &data, &mut f).unwrap();
    assert_eq!((f.width_px, f.height_px), (W, H));
    let (mean, max) = mean_max_abs(&f.pixels, &want);
    assert!(mean < 1.5 && max <= 12, "mean {mean}, max {max}");

    // Webcam MJPEG: no DHT segment (the standard tables are implied), zero padding after EOI.
    let mut bare = strip_huffman_tables(&data);
    assert!(bare.len() < data.len());
    assert!(!bare.windows(2).any(|w| w == [0xFF, 0xC4]));
    bare.extend_from_slice(&[0; 100]);
    // The decoder alone refuses it: the implied standard tables are what make it decode.
    assert!(image::load_from_memory_with_format(&bare, image::ImageFormat::Jpeg).is_err());
    let mut g = GrayFrame::default();
    to_grey(&layout, &bare, &mut g).unwrap();
    assert_eq!(g.pixels, f.pixels);

    // A grey JPEG stays grey.
    let grey = image::GrayImage::from_fn(W, H, grey_ramp_pixel);
    let mut out = Vec::new();
    JpegEncoder::new_with_quality(&mut out, 95)
        .encode_image(&grey)
        .unwrap();
    to_grey(&layout, &out, &mut g).unwrap();
    let (mean, max) = mean_max_abs(&g.pixels, grey.as_raw());
    assert!(mean < 1.5 && max <= 8, "mean {mean}, max {max}");
}

fn grey_ramp_pixel(x: u32, y: u32) -> image::Luma<u8> {
    image::Luma([grey_ramp(x, y)])
}

#[test]
fn garbage_buffers_are_errors_and_leave_the_frame_alone() {
    let mut f = GrayFrame::default();
    let yuyv = RawLayout::packed(PixelFormat::Yuyv, W, H);
    let n = (2 * W * H) as usize;
    for len in [0, 1, n - 1, n / 2, n + 1, 3 * n] {
        let e = to_grey(&yuyv, &vec![0; len], &mut f).unwrap_err();
        assert!(
            matches!(e, CameraError::BufferSize { len: l, expected, .. } if l == len && expected == n),
            "{e}"
        );
        assert_eq!(e.kind(), ErrorKind::Communication);
    }
    // A buffer of another resolution, and a grey buffer read as RGB.
    let other = vec![0; (2 * 32 * 24) as usize];
    assert!(to_grey(&yuyv, &other, &mut f).is_err());
    let grey = vec![0; (W * H) as usize];
    assert!(to_grey(&RawLayout::packed(PixelFormat::Rgb24, W, H), &grey, &mut f).is_err());
    // Layouts that cannot be images.
    for layout in [
        RawLayout::packed(PixelFormat::Grey, 0, H),
        RawLayout::packed(PixelFormat::Mjpeg, W, 0),
        RawLayout {
            stride_bytes: 2 * W - 1,
            ..yuyv
        },
        RawLayout::packed(PixelFormat::Rgb24, u32::MAX, u32::MAX),
    ] {
        let e = to_grey(&layout, &grey, &mut f).unwrap_err();
        assert!(matches!(e, CameraError::BadLayout { .. }), "{e}");
        assert_eq!(e.kind(), ErrorKind::Configuration);
    }
    assert_eq!(f, GrayFrame::default());

    let mj = RawLayout::packed(PixelFormat::Mjpeg, W, H);
    let data = jpeg(&rgb_source(), 90);
    let mut bad: Vec<(String, Vec<u8>)> = vec![
        ("empty".into(), Vec::new()),
        ("random".into(), deterministic_bytes(5000, 1)),
        ("half".into(), data[..data.len() / 2].to_vec()),
        ("no EOI".into(), data[..data.len() - 2].to_vec()),
        ("headers only".into(), data[..200].to_vec()),
    ];
    // Random bytes behind a valid SOI, and a frame whose scan is random.
    let mut soi = vec![0xFF, 0xD8];
    soi.extend(deterministic_bytes(3000, 2));
    bad.push(("SOI + random".into(), soi));
    for seed in 3..20 {
        let mut v = data.clone();
        let start = v.len() / 3;
        let noise = deterministic_bytes(v.len() / 3, seed);
        v[start..start + noise.len()].copy_from_slice(&noise);
        bad.push((format!("scrambled {seed}"), v));
    }
    for (what, bytes) in &bad {
        match to_grey(&mj, bytes, &mut f) {
            Err(CameraError::Jpeg { .. }) => {}
            // A scrambled scan may still decode to some picture; it must then be the right size.
            Ok(()) if what.starts_with("scrambled") => assert_eq!(f.pixels.len(), (W * H) as usize),
            other => panic!("{what}: {other:?}"),
        }
    }
    // A good JPEG of another size than negotiated.
    let small = jpeg(&image::RgbImage::new(16, 8), 90);
    assert!(matches!(
        to_grey(&mj, &small, &mut f),
        Err(CameraError::JpegSize {
            width_px: 16,
            height_px: 8,
            ..
        })
    ));
}

#[test]
fn fourcc_codes_round_trip() {
    for f in PixelFormat::PREFERENCE {
        assert_eq!(PixelFormat::from_fourcc(f.fourcc()), Some(f));
    }
    assert_eq!(PixelFormat::PREFERENCE[0], PixelFormat::Grey);
    assert_eq!(PixelFormat::from_fourcc(*b"JPEG"), Some(PixelFormat::Mjpeg));
    assert_eq!(PixelFormat::from_fourcc(*b"NV12"), None);
}

struct TempDir(PathBuf);

impl TempDir {
    fn new(name: &str) -> Self {
        let p = std::env::temp_dir().join(format!("slp-cameras-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).unwrap();
        Self(p)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn flat(grey: u8) -> image::GrayImage {
    image::GrayImage::from_pixel(W, H, image::Luma([grey]))
}

fn write_jpeg(path: &Path, grey: u8) {
    let rgb = image::DynamicImage::ImageLuma8(flat(grey)).to_rgb8();
    std::fs::write(path, jpeg(&rgb, 95)).unwrap();
}

/// Any camera: capture `n` frames' first pixels and stamps.
fn play<C: Camera>(cam: &mut C, n: usize) -> Vec<Result<(u8, u64), ErrorKind>> {
    let mut f = GrayFrame::default();
    (0..n)
        .map(|_| {
            cam.capture(&mut f)
                .map(|()| {
                    assert_eq!(f.pixels.len(), (f.width_px * f.height_px) as usize);
                    (f.pixels[0], f.stamp_ns)
                })
                .map_err(|e| e.kind())
        })
        .collect()
}

#[test]
fn folder_camera_plays_png_and_jpeg_in_name_order() {
    let dir = TempDir::new("order");
    flat(20).save(dir.0.join("frame-002.png")).unwrap();
    write_jpeg(&dir.0.join("frame-001.jpg"), 10);
    write_jpeg(&dir.0.join("frame-003.JPEG"), 30);
    // Content decides the decoder: a JPEG named .png plays.
    write_jpeg(&dir.0.join("frame-004.png"), 40);
    std::fs::write(dir.0.join("notes.txt"), b"not an image").unwrap();
    std::fs::create_dir(dir.0.join("frame-000.png")).unwrap();
    let cfg = FolderConfig {
        start_ns: 1_000,
        period_ns: 100,
        at_end: AtEnd::Stop,
    };
    let mut cam = FolderCamera::open(&dir.0, cfg).unwrap();
    assert_eq!(cam.info().width_px, W);
    assert_eq!(cam.info().height_px, H);
    assert_eq!(cam.files().len(), 4);
    let got = play(&mut cam, 5);
    let firsts: Vec<u8> = got[..4].iter().map(|r| r.unwrap().0).collect();
    for (g, want) in firsts.iter().zip([10u8, 20, 30, 40]) {
        assert!(g.abs_diff(want) <= 2, "{firsts:?}");
    }
    let stamps: Vec<u64> = got[..4].iter().map(|r| r.unwrap().1).collect();
    assert_eq!(stamps, vec![1_000, 1_100, 1_200, 1_300]);
    assert_eq!(got[4], Err(ErrorKind::InvalidState));
    let mut f = GrayFrame::default();
    let e = cam.capture(&mut f).unwrap_err();
    assert!(
        matches!(e, CameraError::EndOfFolder { played: 4, .. }),
        "{e}"
    );
    assert!(e.to_string().contains("played all 4 images"), "{e}");

    // Looping: stamps keep growing.
    let mut cam = FolderCamera::open(
        &dir.0,
        FolderConfig {
            at_end: AtEnd::Loop,
            ..cfg
        },
    )
    .unwrap();
    let got = play(&mut cam, 9);
    assert!(got.iter().all(Result::is_ok));
    assert_eq!(got[8].unwrap().1, 1_800);
    assert!(got[4].unwrap().0.abs_diff(10) <= 2);
    assert!(cam.last_file().unwrap().ends_with("frame-001.jpg"));
}

#[test]
fn folder_camera_names_the_bad_file_and_goes_on() {
    let dir = TempDir::new("bad");
    flat(10).save(dir.0.join("a.png")).unwrap();
    let good = {
        let mut v = Vec::new();
        flat(0)
            .write_to(&mut std::io::Cursor::new(&mut v), image::ImageFormat::Png)
            .unwrap();
        v
    };
    std::fs::write(dir.0.join("b.png"), &good[..good.len() / 2]).unwrap();
    let mut jpg = Vec::new();
    JpegEncoder::new_with_quality(&mut jpg, 90)
        .encode_image(&flat(0))
        .unwrap();
    std::fs::write(dir.0.join("c.jpg"), &jpg[..jpg.len() - 40]).unwrap();
    std::fs::write(dir.0.join("d.jpeg"), deterministic_bytes(2000, 9)).unwrap();
    image::GrayImage::new(W / 2, H)
        .save(dir.0.join("e.png"))
        .unwrap();
    flat(60).save(dir.0.join("f.png")).unwrap();
    let mut cam = FolderCamera::open(&dir.0, FolderConfig::default()).unwrap();
    let mut f = GrayFrame::default();
    cam.capture(&mut f).unwrap();
    for name in ["b.png", "c.jpg", "d.jpeg"] {
        let e = cam.capture(&mut f).unwrap_err();
        assert!(
            matches!(&e, CameraError::File { path, .. } if path.ends_with(name)),
            "{e}"
        );
        assert!(e.to_string().contains(name), "{e}");
        assert_eq!(e.kind(), ErrorKind::Communication);
        assert_eq!(cam.last_file().unwrap().file_name().unwrap(), name);
    }
    let e = cam.capture(&mut f).unwrap_err();
    assert!(
        matches!(&e, CameraError::SizeChanged { path, width_px, .. } if path.ends_with("e.png") && *width_px == W / 2),
        "{e}"
    );
    // The frame still holds the last good image; the next file plays.
    assert_eq!(f.pixels[0], 10);
    cam.capture(&mut f).unwrap();
    assert_eq!(f.pixels[0], 60);
    assert_eq!(f.stamp_ns, 5 * FolderConfig::default().period_ns);

    // A corrupt first file fails the open, naming it; so do an empty and a missing folder.
    let first_bad = TempDir::new("first-bad");
    std::fs::write(first_bad.0.join("0.png"), b"\x89PNG\r\n\x1a\n garbage").unwrap();
    let e = FolderCamera::open(&first_bad.0, FolderConfig::default()).unwrap_err();
    assert!(e.to_string().contains("0.png"), "{e}");
    let empty = TempDir::new("empty");
    std::fs::write(empty.0.join("readme.md"), b"no images").unwrap();
    let e = FolderCamera::open(&empty.0, FolderConfig::default()).unwrap_err();
    assert!(matches!(e, CameraError::EmptyFolder { .. }), "{e}");
    let missing = empty.0.join("missing");
    let e = FolderCamera::open(&missing, FolderConfig::default()).unwrap_err();
    assert!(matches!(e, CameraError::FolderUnreadable { .. }), "{e}");
    assert_eq!(e.kind(), ErrorKind::Configuration);
}

#[test]
fn decode_image_reads_jpeg_by_content() {
    let src = rgb_source();
    let data = jpeg(&src, 95);
    let img = decode_image(&data, "frame.png").unwrap();
    assert_eq!(img.dimensions(), (W, H));
    // `decode_image` uses the image crate's luma (BT.709 weights): close to BT.601 on this
    // picture, not equal.
    let luma709 = image::DynamicImage::ImageRgb8(src).to_luma8();
    let (mean, _) = mean_max_abs(img.as_raw(), luma709.as_raw());
    assert!(mean < 2.0, "{mean}");
    for cut in [data.len() / 2, data.len() - 2, 3] {
        let e = decode_image(&data[..cut], "cut.jpg").unwrap_err();
        assert!(
            matches!(&e, PerceptionError::Decode { source_name, .. } if source_name == "cut.jpg"),
            "{e}"
        );
    }
    assert!(decode_image(&deterministic_bytes(500, 4), "noise").is_err());
}
