//! The whole identification pipeline (threshold, Canny, contours, rotated rectangles, filters,
//! sub-pixel sides) on a 640 x 480 frame of the built-in `three-boxes` scenario; the same with
//! Canny on the whole frame instead of blob windows; and without the sub-pixel refinement. Each
//! through `identify` (fresh buffers per frame) and through an `Identifier` that keeps its
//! buffers between frames (`_kept`).
#![allow(missing_docs, clippy::unwrap_used)]

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Vector3;
use slp_hal::GrayFrame;
use slp_perception::{Identification, Identifier, IdentifyConfig, identify};
use slp_sim::camera::{Renderer, Scene, SceneBox, ScenePusher};
use slp_sim::scenario::Scenario;

fn bench(c: &mut Criterion) {
    let s = Scenario::builtin("three-boxes").unwrap();
    let scene = Scene {
        boxes: s
            .boxes
            .iter()
            .map(|b| SceneBox {
                pose: b.start,
                size_m: b.size_m,
                base_z_m: 0.0,
            })
            .collect(),
        pusher: Some(ScenePusher {
            center_m: Vector3::new(0.30, 0.15, 0.02),
            radius_m: 0.015,
        }),
        stamp_ns: 0,
    };
    let mut frame = GrayFrame::default();
    Renderer::new(&s.camera, &s.table, s.seed)
        .unwrap()
        .render(&scene, &mut frame);
    let cfg = IdentifyConfig::default();
    assert_eq!(identify(&frame, &cfg).unwrap().detections.len(), 3);
    c.bench_function("identify_640x480_three_boxes", |b| {
        b.iter(|| identify(&frame, &cfg).unwrap());
    });
    let paper = IdentifyConfig {
        refine: false,
        ..cfg
    };
    let whole = IdentifyConfig {
        blob_windows: false,
        ..cfg
    };
    c.bench_function("identify_640x480_three_boxes_whole_frame", |b| {
        b.iter(|| identify(&frame, &whole).unwrap());
    });
    c.bench_function("identify_640x480_three_boxes_no_refine", |b| {
        b.iter(|| identify(&frame, &paper).unwrap());
    });
    let mut identifier = Identifier::new();
    let mut out = Identification::default();
    for (name, cfg) in [
        ("identify_640x480_three_boxes_kept", cfg),
        ("identify_640x480_three_boxes_whole_frame_kept", whole),
        ("identify_640x480_three_boxes_no_refine_kept", paper),
    ] {
        c.bench_function(name, |b| {
            b.iter(|| identifier.identify_into(&frame, &cfg, &mut out).unwrap());
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
