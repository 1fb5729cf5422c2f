//! The simulated camera as the robot's side uses it, for the integration tests: calibrated from
//! rendered images of the pusher's marker, and a box's pose from a rendered image through
//! identification and the 3-D fit. The scenes are rendered directly (no arm): what is under
//! test is what perception makes of the images, not the arm reaching the points (that is in
//! `tests/e2e/perceive.rs`).
#![allow(clippy::unwrap_used)]

use nalgebra::Vector3;
use slp::runtime::calibration::{calibration_plane_z_m, calibration_targets};
use slp_hal::{GrayFrame, PlanarPose};
use slp_perception::identify::frame_to_image;
use slp_perception::{
    Calibration, FitConfig, IdentifyConfig, Pipeline, PipelineConfig, fit_box, identify,
};
use slp_sim::camera::{Renderer, Scene, SceneBox, ScenePusher};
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
    let (fit, held) = calibration_targets(calibration_plane_z_m(&s.lab()));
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

/// One box's pose as the camera of `s` sees it: the box of `size_m` standing on the table at
/// `truth`, alone in the view (the pusher lifted out of it), rendered with noise seed `seed`,
/// identified and fitted in 3-D with `cal`'s projective camera. The fit gives the length axis,
/// so its heading is known modulo pi (pi/2 for a square footprint); it is returned on the branch
/// nearest `near_rad`.
///
/// # Errors
/// What failed, when the image does not give exactly one detection or the 3-D fit fails: the
/// caller is to fail, not to fall back on the truth.
pub fn observe_box(
    s: &Scenario,
    cal: &Calibration,
    size_m: [f64; 3],
    truth: PlanarPose,
    seed: u64,
    near_rad: f64,
) -> Result<PlanarPose, String> {
    let cam = cal
        .projective
        .as_ref()
        .ok_or("the calibration has no projective camera")?;
    let scene = Scene {
        boxes: vec![SceneBox {
            pose: truth,
            size_m,
            base_z_m: 0.0,
        }],
        pusher: None,
        stamp_ns: 0,
    };
    let mut frame = GrayFrame::default();
    Renderer::new(&s.camera, &s.table, seed)
        .map_err(|e| e.to_string())?
        .render(&scene, &mut frame);
    let id = identify(&frame, &IdentifyConfig::default()).map_err(|e| e.to_string())?;
    let [det] = id.detections.as_slice() else {
        return Err(format!(
            "{} detections, not 1 (rejections {:?})",
            id.detections.len(),
            id.rejections
        ));
    };
    let b = fit_box(det, cam, &FitConfig::default()).ok_or("the 3-D box fit failed")?;
    let period = if (size_m[0] - size_m[1]).abs() < 1e-9 {
        std::f64::consts::FRAC_PI_2
    } else {
        std::f64::consts::PI
    };
    let p = b.footprint.pose;
    let theta = p.theta_rad + period * ((near_rad - p.theta_rad) / period).round();
    Ok(PlanarPose::new(p.x_m, p.y_m, theta))
}

/// The scenario's boxes at their start poses, alone on the table (no pusher), stamped
/// `stamp_ns`.
#[must_use]
pub fn start_scene(s: &Scenario, stamp_ns: u64) -> Scene {
    Scene {
        boxes: s
            .boxes
            .iter()
            .map(|b| SceneBox {
                pose: b.start,
                size_m: b.size_m,
                base_z_m: 0.0,
            })
            .collect(),
        pusher: None,
        stamp_ns,
    }
}
