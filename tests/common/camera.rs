//! The simulated camera as the robot's side uses it, for the integration tests: calibrated from
//! rendered images of the pusher's marker. The scenes are rendered directly (no arm): what is under
//! test is what perception makes of the images, not the arm reaching the points (that is in
//! `tests/e2e/perceive.rs`).
#![allow(clippy::unwrap_used)]

use nalgebra::Vector3;
use slp::cli_perceive::calibration_targets;
use slp_hal::GrayFrame;
use slp_perception::identify::frame_to_image;
use slp_perception::{Calibration, Pipeline, PipelineConfig};
use slp_sim::camera::{Renderer, Scene, ScenePusher};
use slp_sim::scenario::Scenario;

/// The camera of `s` calibrated as `slp perceive` and the mission calibrate it: the marker
/// imaged at the points of [`calibration_targets`] (rendered with the pusher alone in view,
/// noise seed `s.seed`), found and the calibration solved by the perception library's
/// [`Pipeline`], as the perception node does. Panics, naming the point, when a marker is not
/// found.
pub fn calibrate(s: &Scenario) -> Calibration {
    let mut renderer = Renderer::new(&s.camera, &s.table, s.seed).unwrap();
    let mut frame = GrayFrame::default();
    let mut pipeline = Pipeline::new(Vec::new(), PipelineConfig::default());
    let (fit, held) = calibration_targets();
    for &w in fit.iter().chain(&held) {
        let scene = Scene {
            boxes: vec![],
            pusher: Some(ScenePusher {
                center_m: Vector3::from(w),
                radius_m: s.pusher.radius_m,
            }),
            stamp_ns: 0,
        };
        renderer.render(&scene, &mut frame);
        let img = frame_to_image(&frame).unwrap();
        pipeline
            .add_marker(&img, w)
            .unwrap_or_else(|e| panic!("calibration marker at {w:?}: {e}"));
    }
    pipeline
        .calibrate(held.len(), s.camera.resolution)
        .unwrap_or_else(|e| panic!("calibration of {}: {e}", s.name));
    pipeline.calibration().unwrap().clone()
}
