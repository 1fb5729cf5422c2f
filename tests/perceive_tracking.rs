//! Tracking through the simulator's physics: boxes slide on the table (driven by
//! `Sim::set_box_velocity`, friction and contacts as simulated), the simulated camera renders
//! each snapshot, identification and the 3D fit place the boxes, the tracker keeps ids. Two equal
//! boxes swap places passing 3 cm apart; a third leaves the view and comes back.
#![allow(missing_docs, clippy::unwrap_used)]

mod common;

use nalgebra::Vector3;
use slp_control::RobotModel;
use slp_hal::{BoxFootprint, Camera, GrayFrame, JointVec};
use slp_perception::{FitConfig, IdentifyConfig, Tracker, TrackerConfig, fit_box, identify};
use slp_sim::camera::Scene;
use slp_sim::scenario::Scenario;
use slp_sim::{Sim, SimCamera, SimConfig};

const SCENARIO: &str = r#"
name = "swap"
seed = 11
[table]
center = [0.45, 0.0]
size = [0.50, 0.70]
[camera]
noise_std = 2.0
[[box]]
size = [0.08, 0.05, 0.05]
mass = 0.3
friction = 0.4
start = [0.38, 0.04, 0.0]
goal = [0.52, 0.04, 0.0]
[[box]]
size = [0.08, 0.05, 0.05]
mass = 0.3
friction = 0.4
start = [0.52, -0.04, 0.0]
goal = [0.38, -0.04, 0.0]
[[box]]
size = [0.12, 0.05, 0.05]
mass = 0.5
friction = 0.3
start = [0.45, -0.25, 0.5]
goal = [0.45, -0.25, 0.5]
"#;

#[test]
fn ids_survive_a_swap_and_a_trip_out_of_view() {
    let s = Scenario::from_toml_str(SCENARIO, "swap").unwrap();
    // The projective camera from marker images at known points (the arm's part is tested in
    // `tests/e2e/perceive.rs`; here only the tracking is under test).
    let cam = common::camera::calibrate(&s).projective.unwrap();
    let model = RobotModel::lwa3().unwrap();
    // The arm folded up out of the way.
    let q = JointVec::from_column_slice(&[0.0, -0.3, 0.0, 0.6, 0.0, 0.3, 0.0]);
    let mut sim = Sim::new(&model, &s, &SimConfig::default(), &q).unwrap();
    let mut camera = SimCamera::for_scenario(&s).unwrap();
    let mut tracker = Tracker::new(TrackerConfig::default());
    let mut frame = GrayFrame::default();
    let mut id_of: Vec<Option<usize>> = vec![None; 3];
    let steps_per_frame = 50;
    let frames = 60;
    let mut out_of_view_frames = 0;
    for k in 0..frames {
        // Drive: boxes 0 and 1 at 5 cm/s in opposite directions along x (2.8 s to swap);
        // box 2 out of the view towards -y (26 cm past its edge at y = -0.69) and back.
        let v2 = if k < 20 {
            -0.7
        } else if k < 40 {
            0.7
        } else {
            0.0
        };
        for _ in 0..steps_per_frame {
            sim.set_box_velocity(0, [if k < 56 { 0.05 } else { 0.0 }, 0.0], 0.0);
            sim.set_box_velocity(1, [if k < 56 { -0.05 } else { 0.0 }, 0.0], 0.0);
            sim.set_box_velocity(2, [0.0, v2], 0.0);
            sim.step(&JointVec::zeros());
        }
        let mut scene = Scene::from_sim(&sim, &s);
        scene.pusher = None; // The folded arm is above the camera's view of the table.
        camera.set_scene(scene);
        camera.capture(&mut frame).unwrap();
        let id = identify(&frame, &IdentifyConfig::default()).unwrap();
        let fitted: Vec<_> = id
            .detections
            .iter()
            .filter_map(|d| fit_box(d, &cam, &FitConfig::default()))
            .collect();
        let obs: Vec<BoxFootprint> = fitted.iter().map(|b| b.footprint).collect();
        let (ids, _) = tracker.update(&obs);
        let truth = sim.box_poses();
        let in_view = (0..3)
            .filter(|&i| {
                camera
                    .model()
                    .sees(&Vector3::new(truth[i].x_m, truth[i].y_m, 0.05))
            })
            .count();
        if in_view < 3 {
            out_of_view_frames += 1;
        }
        for (o, tid) in obs.iter().zip(&ids) {
            let (i, d) = truth
                .iter()
                .enumerate()
                .map(|(i, p)| (i, (p.x_m - o.pose.x_m).hypot(p.y_m - o.pose.y_m)))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .unwrap();
            assert!(d < 0.003, "frame {k}: box {i} placed {d} m off");
            match id_of[i] {
                None => id_of[i] = Some(*tid),
                Some(want) => assert_eq!(want, *tid, "frame {k}: true box {i}"),
            }
        }
    }
    let truth = sim.box_poses();
    // They did swap, and box 2 did leave the view and come back.
    assert!(truth[0].x_m > 0.50 && truth[1].x_m < 0.40, "{truth:?}");
    assert!(out_of_view_frames >= 5, "{out_of_view_frames}");
    assert_eq!(id_of.iter().flatten().count(), 3);
}
