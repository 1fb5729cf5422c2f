//! Perception against the simulator's truth: the camera renders the built-in scenarios, the
//! calibration sees only marker images and the pusher positions, identification sees only the
//! frame; the errors are measured here, from the outside.
#![allow(missing_docs, clippy::unwrap_used)]

use nalgebra::Vector3;
use slp_hal::{GrayFrame, PlanarPose};
use slp_perception::calib::{MarkerConfig, find_marker};
use slp_perception::identify::frame_to_image;
use slp_perception::{
    Calibration, Correspondence, FitConfig, IdentifyConfig, fit_box, identify, rect_to_plane,
};
use slp_sim::camera::{Renderer, Scene, SceneBox, ScenePusher};
use slp_sim::scenario::Scenario;

/// Calibration points: a 4 x 3 grid at push height and 6 points higher up; held out: 5 more.
pub fn calibration_points() -> (Vec<[f64; 3]>, Vec<[f64; 3]>) {
    let mut fit = Vec::new();
    for &x in &[0.25, 0.38, 0.52, 0.65] {
        for &y in &[-0.28, 0.0, 0.28] {
            fit.push([x, y, 0.02]);
        }
    }
    for &(x, y) in &[(0.30, -0.2), (0.60, 0.2), (0.45, 0.0)] {
        fit.push([x, y, 0.12]);
        fit.push([x + 0.03, y - 0.05, 0.22]);
    }
    let held = vec![
        [0.31, 0.14, 0.02],
        [0.58, -0.14, 0.02],
        [0.45, 0.30, 0.02],
        [0.22, -0.05, 0.02],
        [0.50, 0.10, 0.15],
    ];
    (fit, held)
}

fn calibrate(s: &Scenario) -> Calibration {
    let mut r = Renderer::new(&s.camera, &s.table, s.seed).unwrap();
    let mut frame = GrayFrame::default();
    let mut measure = |w: [f64; 3]| {
        let scene = Scene {
            boxes: vec![],
            pusher: Some(ScenePusher {
                center_m: Vector3::from(w),
                radius_m: s.pusher.radius_m,
            }),
            stamp_ns: 0,
        };
        r.render(&scene, &mut frame);
        let img = frame_to_image(&frame).unwrap();
        Correspondence {
            world_m: w,
            image_px: find_marker(&img, &MarkerConfig::default()).unwrap(),
        }
    };
    let (fit, held) = calibration_points();
    let fit: Vec<_> = fit.into_iter().map(&mut measure).collect();
    let held: Vec<_> = held.into_iter().map(&mut measure).collect();
    Calibration::solve(&fit, &held, s.camera.resolution).unwrap()
}

fn ang_err(a: f64, b: f64, period: f64) -> f64 {
    let d = (a - b).rem_euclid(period);
    d.min(period - d)
}

#[test]
fn builtin_scenarios_meet_the_accuracy_targets() {
    for name in Scenario::builtin_names() {
        let s = Scenario::builtin(name).unwrap();
        let cal = calibrate(&s);
        let cam = cal.projective.unwrap();
        println!(
            "{name}: map {:?} affine {:.4} m homography {:.4?} m projective {:.3?} px corner {:.4?} m",
            cal.map,
            cal.affine_residual_m,
            cal.homography_residual_m,
            cal.projective_residual_px,
            cal.affine_corner_error_m
        );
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
                center_m: Vector3::new(0.15, 0.30, 0.10),
                radius_m: 0.015,
            }),
            stamp_ns: 0,
        };
        let mut frame = GrayFrame::default();
        Renderer::new(&s.camera, &s.table, s.seed)
            .unwrap()
            .render(&scene, &mut frame);
        let id = identify(&frame, &IdentifyConfig::default()).unwrap();
        assert_eq!(
            id.detections.len(),
            s.boxes.len(),
            "{name}: {:?}",
            id.rejections
        );
        for det in &id.detections {
            let b3 = fit_box(det, &cam, &FitConfig::default()).unwrap();
            let plane = rect_to_plane(&det.rect, |uv| cal.image_to_plane(uv));
            // The truth nearest the estimate.
            let (i, t) = s
                .boxes
                .iter()
                .enumerate()
                .min_by(|a, b| {
                    let da = (a.1.start.x_m - b3.x_m).hypot(a.1.start.y_m - b3.y_m);
                    let db = (b.1.start.x_m - b3.x_m).hypot(b.1.start.y_m - b3.y_m);
                    da.total_cmp(&db)
                })
                .unwrap();
            let truth: PlanarPose = t.start;
            let square = (t.size_m[0] - t.size_m[1]).abs() < 1e-6;
            let period = if square {
                std::f64::consts::FRAC_PI_2
            } else {
                std::f64::consts::PI
            };
            let pos = (truth.x_m - b3.x_m).hypot(truth.y_m - b3.y_m);
            let ang = ang_err(truth.theta_rad, b3.theta_rad, period);
            let size = (b3.length_m - t.size_m[0])
                .abs()
                .max((b3.breadth_m - t.size_m[1]).abs());
            let ppos = (truth.x_m - plane.x_m).hypot(truth.y_m - plane.y_m);
            println!(
                "  box {i}: 3D pos {:.2} mm ang {:.3} deg size {:.2} mm h {:.1} mm (true {:.1}, seen {}) rms {:.2} px | plane pos {:.2} mm size {:.2} mm",
                pos * 1e3,
                ang.to_degrees(),
                size * 1e3,
                b3.height_m * 1e3,
                t.size_m[2] * 1e3,
                b3.height_observed,
                b3.rms_px,
                ppos * 1e3,
                (plane.length_m - t.size_m[0])
                    .abs()
                    .max((plane.breadth_m - t.size_m[1]).abs())
                    * 1e3
            );
            assert!(pos <= 0.002, "{name} box {i}: position error {pos}");
            assert!(
                ang <= 1f64.to_radians(),
                "{name} box {i}: angle error {ang}"
            );
            assert!(size <= 0.003, "{name} box {i}: size error {size}");
        }
    }
}
