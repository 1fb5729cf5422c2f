//! Garbage in: all black, all white, pure noise, wrong sizes, truncated and non-image files give
//! a clear error or an empty result, never a panic.
#![allow(missing_docs, clippy::unwrap_used)]

use slp_hal::GrayFrame;
use slp_perception::calib::{MarkerConfig, find_marker};
use slp_perception::identify::frame_to_image;
use slp_perception::{
    Calibration, Correspondence, IdentifyConfig, PerceptionError, decode_image, identify,
    identify_image,
};

fn frame(w: u32, h: u32, f: impl Fn(usize) -> u8) -> GrayFrame {
    GrayFrame {
        width_px: w,
        height_px: h,
        stamp_ns: 0,
        pixels: (0..(w * h) as usize).map(f).collect(),
    }
}

fn noise(i: usize) -> u8 {
    let mut z = (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 31)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    (z >> 56) as u8
}

#[test]
fn uniform_images_give_nothing() {
    for grey in [0u8, 255, 128, 180, 181] {
        let id = identify(&frame(640, 480, |_| grey), &IdentifyConfig::default()).unwrap();
        assert!(id.detections.is_empty(), "grey {grey}");
    }
    let img = frame_to_image(&frame(640, 480, |_| 0)).unwrap();
    assert!(matches!(
        find_marker(&img, &MarkerConfig::default()),
        Err(PerceptionError::MarkerNotFound { .. })
    ));
    // All white is one huge blob, not a marker.
    let img = frame_to_image(&frame(640, 480, |_| 255)).unwrap();
    assert!(find_marker(&img, &MarkerConfig::default()).is_err());
}

#[test]
fn pure_noise_gives_no_boxes() {
    for cfg in [
        IdentifyConfig::default(),
        IdentifyConfig {
            threshold: slp_perception::identify::ThresholdMode::Otsu,
            ..IdentifyConfig::default()
        },
    ] {
        let id = identify(&frame(640, 480, noise), &cfg).unwrap();
        assert!(id.detections.is_empty(), "{:?}", id.detections.len());
    }
    // Coarse noise: 8 x 8 blocks of random grey make blob shapes, still not boxes.
    let id = identify(
        &frame(640, 480, |i| noise((i % 640) / 8 + 1000 * ((i / 640) / 8))),
        &IdentifyConfig::default(),
    )
    .unwrap();
    for d in &id.detections {
        assert!(d.area_ratio > 0.85);
    }
}

#[test]
fn malformed_frames_are_errors() {
    let mut f = frame(640, 480, |_| 0);
    f.pixels.truncate(1000);
    assert!(matches!(
        identify(&f, &IdentifyConfig::default()),
        Err(PerceptionError::BadFrame { len: 1000, .. })
    ));
    let empty = GrayFrame::default();
    assert!(matches!(
        identify(&empty, &IdentifyConfig::default()),
        Err(PerceptionError::BadFrame { .. })
    ));
    // Tiny and odd sizes work (nothing found) without panicking.
    for (w, h) in [(1, 1), (2, 3), (7, 640), (640, 1)] {
        let id = identify(&frame(w, h, noise), &IdentifyConfig::default()).unwrap();
        assert!(id.detections.is_empty());
    }
}

#[test]
fn bad_config_is_an_error() {
    let cfg = IdentifyConfig {
        min_area_ratio: f64::NAN,
        ..IdentifyConfig::default()
    };
    assert!(matches!(
        identify(&frame(8, 8, |_| 0), &cfg),
        Err(PerceptionError::BadConfig {
            field: "min_area_ratio",
            ..
        })
    ));
}

/// Regression: a Canny low threshold of zero passed the check, and imageproc's Canny then
/// panicked on the first frame with a blob.
#[test]
fn regression_a_zero_canny_low_threshold_is_refused_not_a_panic() {
    let cfg = IdentifyConfig {
        canny_low: 0.0,
        ..IdentifyConfig::default()
    };
    let blob = frame(64, 48, |p| {
        if (20..40).contains(&(p % 64)) {
            230
        } else {
            20
        }
    });
    let err = identify(&blob, &cfg).unwrap_err();
    assert!(
        matches!(
            err,
            PerceptionError::BadConfig {
                field: "canny_low",
                ..
            }
        ),
        "{err:?}"
    );
    assert!(
        err.to_string().contains("0 < canny_low <= canny_high"),
        "{err}"
    );
}

#[test]
fn truncated_and_foreign_files_are_decode_errors() {
    let img = image::GrayImage::from_fn(64, 48, |x, y| image::Luma([(x + y) as u8]));
    let mut png = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .unwrap();
    let ok = decode_image(&png, "ok.png").unwrap();
    assert_eq!(ok.dimensions(), (64, 48));
    assert!(
        identify_image(&ok, &IdentifyConfig::default())
            .unwrap()
            .detections
            .is_empty()
    );
    for cut in [0, 8, 30, png.len() / 2, png.len() - 13] {
        let e = decode_image(&png[..cut], "cut.png").unwrap_err();
        assert!(matches!(e, PerceptionError::Decode { .. }), "{cut}: {e}");
        assert!(e.to_string().contains("cut.png"));
    }
    assert!(decode_image(b"not an image at all", "x.txt").is_err());
    assert!(slp_perception::load_image(std::path::Path::new("/nonexistent/x.png")).is_err());
}

#[test]
fn degenerate_calibrations_are_errors() {
    let c = |x: f64, y: f64, u: f64, v: f64| Correspondence {
        world_m: [x, y, 0.02],
        image_px: [u, v],
    };
    // Collinear.
    let line = [
        c(0.3, 0.0, 100.0, 100.0),
        c(0.4, 0.0, 200.0, 100.0),
        c(0.5, 0.0, 300.0, 100.0),
    ];
    assert!(matches!(
        Calibration::solve(&line, &line[..1], [640, 480]),
        Err(PerceptionError::Degenerate { .. })
    ));
    // Too few; NaN.
    assert!(matches!(
        Calibration::solve(&line[..2], &line[..1], [640, 480]),
        Err(PerceptionError::TooFewPoints { .. })
    ));
    let nan = [c(f64::NAN, 0.0, 1.0, 1.0)];
    assert!(matches!(
        Calibration::solve(&nan, &line[..1], [640, 480]),
        Err(PerceptionError::NotFinite { .. })
    ));
    assert!(matches!(
        Calibration::from_json("{\"resolution\": 3}", "cal.json"),
        Err(PerceptionError::BadCalibration { .. })
    ));
}
