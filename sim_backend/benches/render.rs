//! Time to render one 640 x 480 frame of the built-in `three-boxes` scenario (noise on, the
//! pusher in view), and the same with a 1-pixel blur.
#![allow(missing_docs, clippy::unwrap_used)]

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Vector3;
use slp_hal::GrayFrame;
use slp_sim::camera::{Renderer, Scene, SceneBox, ScenePusher};
use slp_sim::scenario::Scenario;

fn render(c: &mut Criterion) {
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
            center_m: Vector3::new(0.5, 0.1, 0.02),
            radius_m: 0.015,
        }),
        stamp_ns: 0,
    };
    let mut frame = GrayFrame::default();
    let mut r = Renderer::new(&s.camera, &s.table, s.seed).unwrap();
    c.bench_function("render_640x480_three_boxes", |b| {
        b.iter(|| r.render(&scene, &mut frame));
    });
    let mut spec = s.camera;
    spec.blur_px = 1.0;
    let mut r = Renderer::new(&spec, &s.table, s.seed).unwrap();
    c.bench_function("render_640x480_three_boxes_blur1", |b| {
        b.iter(|| r.render(&scene, &mut frame));
    });
}

criterion_group!(benches, render);
criterion_main!(benches);
