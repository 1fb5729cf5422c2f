//! Perception against the simulator's truth: the camera renders the built-in scenarios, the
//! calibration sees only marker images and the pusher positions, identification sees only the
//! frame; the errors are measured here, from the outside.
#![allow(missing_docs, clippy::unwrap_used)]

use nalgebra::Vector3;
use slp_hal::{GrayFrame, PlanarPose};
use slp_perception::calib::{MarkerConfig, find_marker};
use slp_perception::identify::frame_to_image;
use slp_perception::lab_match::{FileBox, MatchConfig, MatchError};
use slp_perception::{
    Calibration, Correspondence, FitConfig, IdentifyConfig, PerceptionError, Pipeline,
    PipelineConfig, fit_box, identify, rect_to_plane,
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

#[test]
fn builtin_scenarios_meet_the_accuracy_targets() {
    for name in Scenario::builtin_names() {
        check_accuracy(&Scenario::builtin(name).unwrap());
    }
}

#[test]
fn a_blurred_unevenly_lit_camera_still_meets_the_targets() {
    let mut s = Scenario::builtin("three-boxes").unwrap();
    s.camera.blur_px = 0.8;
    s.camera.lighting_gradient = 0.08;
    check_accuracy(&s);
}

fn check_accuracy(s: &Scenario) {
    check_accuracy_within(s, 0.002, 0.003);
}

/// The angle target (1 degree) with bounds on position and size, m.
fn check_accuracy_within(s: &Scenario, pos_max_m: f64, size_max_m: f64) {
    let name = &s.name;
    {
        let cal = calibrate(s);
        let cam = cal.projective.unwrap();
        println!(
            "{name}: map {:?} affine {:.4} m homography {:.4?} m projective {:.3?} px corner {:.4?} m",
            cal.map,
            cal.affine_residual_m,
            cal.homography_residual_m,
            cal.projective_residual_px,
            cal.affine_corner_error_m
        );
        let frame = frame_at_starts(
            s,
            Some(ScenePusher {
                center_m: Vector3::new(0.15, 0.30, 0.10),
                radius_m: 0.015,
            }),
        );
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
                    let c = b3.footprint.pose;
                    let da = (a.1.start.x_m - c.x_m).hypot(a.1.start.y_m - c.y_m);
                    let db = (b.1.start.x_m - c.x_m).hypot(b.1.start.y_m - c.y_m);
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
            let f = b3.footprint;
            let pos = (truth.x_m - f.pose.x_m).hypot(truth.y_m - f.pose.y_m);
            let ang = slp_hal::math::angle_error(truth.theta_rad, f.pose.theta_rad, period);
            let size = (f.length_m - t.size_m[0])
                .abs()
                .max((f.width_m - t.size_m[1]).abs());
            let ppos = (truth.x_m - plane.pose.x_m).hypot(truth.y_m - plane.pose.y_m);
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
                    .max((plane.width_m - t.size_m[1]).abs())
                    * 1e3
            );
            assert!(pos <= pos_max_m, "{name} box {i}: position error {pos}");
            assert!(
                ang <= 1f64.to_radians(),
                "{name} box {i}: angle error {ang}"
            );
            assert!(size <= size_max_m, "{name} box {i}: size error {size}");
        }
    }
}

fn render(s: &Scenario, boxes: &[SceneBox], pusher: Option<[f64; 3]>, frame: &mut GrayFrame) {
    let scene = Scene {
        boxes: boxes.to_vec(),
        pusher: pusher.map(|p| ScenePusher {
            center_m: Vector3::from(p),
            radius_m: 0.015,
        }),
        stamp_ns: 0,
    };
    Renderer::new(&s.camera, &s.table, s.seed)
        .unwrap()
        .render(&scene, frame);
}

#[test]
fn tilted_camera_shows_the_affine_error() {
    let mut s = Scenario::builtin("three-boxes").unwrap();
    s.camera.tilt_deg = 8.0;
    let cal = calibrate(&s);
    let corner = cal.affine_corner_error_m.unwrap();
    let h = cal.homography_residual_m.unwrap();
    println!(
        "tilt 8 deg: affine {:.4} m, homography {h:.5} m, affine at corners {corner:.4} m",
        cal.affine_residual_m
    );
    assert_eq!(cal.map, slp_perception::MapKind::Homography);
    assert!(h < 0.0005 && cal.affine_residual_m > 4.0 * h && corner > 0.005);
    // The 3D fit still meets the targets through the tilted camera.
    let b = s.boxes[0];
    let mut frame = GrayFrame::default();
    render(
        &s,
        &[SceneBox {
            pose: b.start,
            size_m: b.size_m,
            base_z_m: 0.0,
        }],
        None,
        &mut frame,
    );
    let id = identify(&frame, &IdentifyConfig::default()).unwrap();
    let b3 = fit_box(
        &id.detections[0],
        &cal.projective.unwrap(),
        &FitConfig::default(),
    )
    .unwrap();
    let c = b3.footprint.pose;
    assert!((c.x_m - b.start.x_m).hypot(c.y_m - b.start.y_m) < 0.002);
}

#[test]
fn straight_down_the_plane_map_is_affine() {
    // A camera looking straight down at a horizontal plane is an exact affine map of it: the
    // paper's 0.5 cm comes from the tilt of a real camera and from the objects' heights.
    let s = Scenario::builtin("one-box").unwrap();
    let cal = calibrate(&s);
    assert!(cal.affine_residual_m < 0.0005 && cal.affine_corner_error_m.unwrap() < 0.001);
}

#[test]
fn arm_over_a_box_and_border_boxes_are_rejected_with_reasons() {
    use slp_perception::identify::RejectReason;
    let s = Scenario::builtin("one-box").unwrap();
    let b = s.boxes[0];
    let mut frame = GrayFrame::default();
    render(
        &s,
        &[SceneBox {
            pose: b.start,
            size_m: b.size_m,
            base_z_m: 0.0,
        }],
        Some([0.47, 0.01, 0.07]),
        &mut frame,
    );
    let id = identify(&frame, &IdentifyConfig::default()).unwrap();
    assert!(id.detections.is_empty());
    assert!(
        id.rejections
            .iter()
            .any(|r| r.reason == RejectReason::ArmInView),
        "{:?}",
        id.rejections
    );
    // Half out of the view (image right edge is world y = -0.69 at the table).
    let edge = SceneBox {
        pose: PlanarPose::new(0.45, -0.66, 0.2),
        size_m: b.size_m,
        base_z_m: 0.0,
    };
    render(&s, &[edge], None, &mut frame);
    let id = identify(&frame, &IdentifyConfig::default()).unwrap();
    assert!(id.detections.is_empty());
    assert!(
        id.rejections
            .iter()
            .any(|r| r.reason == RejectReason::TouchesBorder),
        "{:?}",
        id.rejections
    );
}

#[test]
fn boxes_one_pixel_apart_are_split_not_merged() {
    let s = Scenario::builtin("hinged-pair").unwrap();
    // 1.5 mm apart (under a pixel): the threshold keeps them apart, Canny's blurred edge curves
    // join across the gap into one contour around both.
    let size = [0.08, 0.05, 0.04];
    let boxes = [
        SceneBox {
            pose: PlanarPose::new(0.45, 0.043, 0.0),
            size_m: size,
            base_z_m: 0.0,
        },
        SceneBox {
            pose: PlanarPose::new(0.45, -0.0085, 0.0),
            size_m: size,
            base_z_m: 0.0,
        },
    ];
    let mut frame = GrayFrame::default();
    render(&s, &boxes, None, &mut frame);
    let id = identify(&frame, &IdentifyConfig::default()).unwrap();
    assert!(
        id.rejections
            .iter()
            .any(|r| r.reason == slp_perception::identify::RejectReason::Merged { blobs: 2 }),
        "{:?}",
        id.rejections
    );
    assert!(id.detections.iter().all(|d| d.split));
    assert_eq!(id.detections.len(), 2, "{:?}", id.rejections);
    for d in &id.detections {
        assert!((d.rect.length_px - d.rect.breadth_px).abs() > 5.0);
    }
}

#[test]
fn tracking_keeps_ids_through_swaps_and_reentry() {
    use slp_hal::BoxFootprint;
    use slp_perception::{Tracker, TrackerConfig};
    let s = Scenario::builtin("three-boxes").unwrap();
    let cal = calibrate(&s);
    let cam = cal.projective.unwrap();
    let mut tracker = Tracker::new(TrackerConfig::default());
    let mut frame = GrayFrame::default();
    // Truth id -> track id, fixed at the first frame.
    let mut id_of: Vec<Option<usize>> = vec![None; 3];
    let eq = [0.08, 0.05, 0.05];
    let long = [0.12, 0.05, 0.05];
    for k in 0..=30 {
        let t = f64::from(k) / 30.0;
        // Boxes 0 and 1 (equal) swap places along x, passing 3 cm apart in y; box 2 slides out
        // of the view (y beyond -0.7) from frame 10 to 20 and comes back.
        let p0 = PlanarPose::new(
            0.38 + 0.16 * t,
            0.1 + 0.03 * (t * std::f64::consts::PI).sin(),
            0.2 * t,
        );
        let p1 = PlanarPose::new(
            0.54 - 0.16 * t,
            0.03 - 0.03 * (t * std::f64::consts::PI).sin(),
            -0.3 * t,
        );
        let y2 = if (10..20).contains(&k) {
            -0.95
        } else {
            -0.25 + 0.002 * f64::from(k)
        };
        let p2 = PlanarPose::new(0.45, y2, 0.5);
        let boxes = [
            SceneBox {
                pose: p0,
                size_m: eq,
                base_z_m: 0.0,
            },
            SceneBox {
                pose: p1,
                size_m: eq,
                base_z_m: 0.0,
            },
            SceneBox {
                pose: p2,
                size_m: long,
                base_z_m: 0.0,
            },
        ];
        render(&s, &boxes, Some([0.15, 0.35, 0.10]), &mut frame);
        let id = identify(&frame, &IdentifyConfig::default()).unwrap();
        let fitted: Vec<_> = id
            .detections
            .iter()
            .filter_map(|d| fit_box(d, &cam, &FitConfig::default()))
            .collect();
        let obs: Vec<BoxFootprint> = fitted.iter().map(|b| b.footprint).collect();
        let (ids, _events) = tracker.update(&obs);
        let expect = if (10..20).contains(&k) { 2 } else { 3 };
        assert_eq!(obs.len(), expect, "frame {k}");
        for (o, tid) in obs.iter().zip(&ids) {
            let truth = boxes
                .iter()
                .enumerate()
                .min_by(|a, b| {
                    (a.1.pose.x_m - o.pose.x_m)
                        .hypot(a.1.pose.y_m - o.pose.y_m)
                        .total_cmp(&(b.1.pose.x_m - o.pose.x_m).hypot(b.1.pose.y_m - o.pose.y_m))
                })
                .unwrap()
                .0;
            match id_of[truth] {
                None => id_of[truth] = Some(*tid),
                Some(want) => assert_eq!(want, *tid, "frame {k}: truth box {truth}"),
            }
        }
    }
}

#[test]
fn blob_windows_give_the_whole_frame_result() {
    for name in Scenario::builtin_names() {
        let s = Scenario::builtin(name).unwrap();
        let boxes: Vec<SceneBox> = s
            .boxes
            .iter()
            .map(|b| SceneBox {
                pose: b.start,
                size_m: b.size_m,
                base_z_m: 0.0,
            })
            .collect();
        let mut frame = GrayFrame::default();
        render(&s, &boxes, Some([0.2, 0.1, 0.1]), &mut frame);
        let on = IdentifyConfig::default();
        let off = IdentifyConfig {
            blob_windows: false,
            ..on
        };
        let a = identify(&frame, &on).unwrap();
        let b = identify(&frame, &off).unwrap();
        assert_eq!(a.detections, b.detections, "{name}");
        let mut ra: Vec<_> = a.rejections.iter().map(|r| format!("{r:?}")).collect();
        let mut rb: Vec<_> = b.rejections.iter().map(|r| format!("{r:?}")).collect();
        ra.sort();
        rb.sort();
        assert_eq!(ra, rb, "{name}");
    }
}

/// The built-in `hinged-pair` (5 mm apart when straight) as a mission leaves it: bent until the
/// near corners are 1.7 mm apart, bent to the hinge's limit (the corners touch: one blob), and
/// straight again after some pushes (one edge curve around box 0 running into the gap). Each is
/// identified as two boxes meeting the angle target, the position within 2.5 mm and the size
/// within 3.5 mm (measured 0.3-2.1 mm and 2.7-3.3 mm): with a neighbour 5 mm away the side faces
/// are hidden, so the 3-D fit takes its default height (50 mm for these 40 mm boxes), and the
/// sides facing the gap are found in a dip that never reaches the table's grey.
#[test]
fn bent_and_touching_hinged_pairs_meet_the_accuracy_targets() {
    let base = Scenario::builtin("hinged-pair").unwrap();
    for (k, poses) in [
        [[0.3507, 0.0919, 0.0092], [0.4353, 0.0987, 0.138]],
        [
            [0.35489, 0.078958, -0.466422],
            [0.434197, 0.049586, -0.264431],
        ],
        [
            [0.451926, -0.095092, -0.203403],
            [0.535243, -0.11192, -0.195958],
        ],
    ]
    .into_iter()
    .enumerate()
    {
        let mut s = base.clone();
        s.name = format!("hinged-pair bent {k}");
        s.hinges.clear();
        for (b, p) in s.boxes.iter_mut().zip(poses) {
            b.start = PlanarPose::new(p[0], p[1], p[2]);
        }
        check_accuracy_within(&s, 0.0025, 0.0035);
    }
}

/// `gen-8-22` (`slp gen --count 30 --boxes 2..3 --seed 8 --hinges 1`) where its mission lost
/// both boxes: the pair bent until box 1's corner pressed into box 0's side.
#[test]
fn a_pair_bent_into_contact_at_a_corner_is_two_boxes() {
    let mut s = Scenario::builtin("hinged-pair").unwrap();
    s.name = "gen-8-22 in contact".into();
    s.hinges.clear();
    for (b, (size, p)) in s.boxes.iter_mut().zip([
        ([0.064, 0.058, 0.058], [0.532_772, 0.190_204, 0.159_927]),
        ([0.081, 0.054, 0.041], [0.603_799, 0.238_301, 0.821_413]),
    ]) {
        b.size_m = size;
        b.start = PlanarPose::new(p[0], p[1], p[2]);
    }
    check_accuracy_within(&s, 0.0025, 0.0035);
}

/// One touching scene: `boxes` (size `[l, w, h]`, pose) rendered with the `one-box` camera, a
/// pipeline labelled 5 mm off each box's centre and given `sizes` observes one frame: the
/// labelled boxes.
fn observe_touching(
    name: &str,
    boxes: &[([f64; 3], [f64; 3])],
    labels: &[[f64; 2]],
    sizes: &[Option<[f64; 3]>],
) -> Vec<slp_perception::PerceivedBox> {
    use slp_perception::{Pipeline, PipelineConfig};
    let s = Scenario::builtin("one-box").unwrap();
    let cal = calibrate(&s);
    let scene: Vec<SceneBox> = boxes
        .iter()
        .map(|(size, p)| SceneBox {
            pose: PlanarPose::new(p[0], p[1], p[2]),
            size_m: *size,
            base_z_m: 0.0,
        })
        .collect();
    let mut frame = GrayFrame::default();
    render(&s, &scene, Some([0.15, 0.30, 0.10]), &mut frame);
    let mut p = Pipeline::new(labels.to_vec(), PipelineConfig::default());
    p.set_sizes(sizes.to_vec());
    p.set_calibration(cal);
    let img = frame_to_image(&frame).unwrap();
    let start = std::time::Instant::now();
    let seen = p.observe(&img, 0).unwrap();
    println!(
        "{name}: observed in {:.1} ms: {} boxes, {} unlabelled, rejections {:?}",
        start.elapsed().as_secs_f64() * 1e3,
        seen.boxes.len(),
        seen.unlabelled.len(),
        seen.identification.rejections
    );
    seen.boxes
}

/// The worst errors of `seen` against `boxes` (label `i` is box `i`): position (m), heading
/// (rad, modulo pi) and size (m, length and width); every box must be seen.
fn touching_errors(
    name: &str,
    boxes: &[([f64; 3], [f64; 3])],
    seen: &[slp_perception::PerceivedBox],
) -> (f64, f64, f64) {
    assert_eq!(seen.len(), boxes.len(), "{name}: {seen:?}");
    let mut worst = (0.0f64, 0.0f64, 0.0f64);
    for (i, (size, p)) in boxes.iter().enumerate() {
        let b = seen.iter().find(|b| b.id == i).unwrap();
        let f = b.footprint;
        let pos = (f.pose.x_m - p[0]).hypot(f.pose.y_m - p[1]);
        let ang = slp_hal::math::angle_error(p[2], f.pose.theta_rad, std::f64::consts::PI);
        let (l, w) = (size[0].max(size[1]), size[0].min(size[1]));
        let sz = (f.length_m - l).abs().max((f.width_m - w).abs());
        println!(
            "  {name} box {i}: pos {:.2} mm ang {:.3} deg size {:.2} mm ({:?}, split {})",
            pos * 1e3,
            ang.to_degrees(),
            sz * 1e3,
            b.placement,
            b.split
        );
        worst = (worst.0.max(pos), worst.1.max(ang), worst.2.max(sz));
    }
    worst
}

/// Two boxes `a` and `b` (sizes) with their centres `d_m` apart along the normal of heading
/// `th_deg`, around `(x, y)`: face to face along their length sides.
fn face_to_face(
    a: [f64; 3],
    b: [f64; 3],
    x: f64,
    y: f64,
    th_deg: f64,
    gap_m: f64,
) -> Vec<([f64; 3], [f64; 3])> {
    let th = th_deg.to_radians();
    let n = [-th.sin(), th.cos()];
    let (ha, hb) = (a[1] / 2.0, b[1] / 2.0);
    // The contact line sits where a's side ends: centres at -(ha + gap/2) and +(hb + gap/2).
    let oa = -(ha + gap_m / 2.0);
    let ob = hb + gap_m / 2.0;
    vec![
        (a, [x + oa * n[0], y + oa * n[1], th]),
        (b, [x + ob * n[0], y + ob * n[1], th]),
    ]
}

fn labels_of(boxes: &[([f64; 3], [f64; 3])]) -> (Vec<[f64; 2]>, Vec<Option<[f64; 3]>>) {
    (
        boxes
            .iter()
            .map(|(_, p)| [p[0] + 0.004, p[1] - 0.003])
            .collect(),
        boxes.iter().map(|(s, _)| Some(*s)).collect(),
    )
}

/// Two 8 x 5 x 5 cm boxes face to face, 0 and 1 mm apart (under a pixel: one blob), aligned
/// with the table and turned 20 degrees, at the touching-pair scenario's place and off the
/// optical axis. Each is found with the centre within 1.5 mm, the heading within 1 degree and
/// the size within 2 mm (measured at most 0.73 mm, 0.06 degrees, 1.56 mm: the size off the axis
/// and aligned with the pixel grid; docs/perception-split.md).
#[test]
fn boxes_face_to_face_are_split_into_the_known_boxes() {
    let size = [0.08, 0.05, 0.05];
    for (x, y) in [(0.45, 0.0), (0.36, 0.17)] {
        for th in [0.0, 20.0] {
            for gap in [0.0, 0.001] {
                let name = format!("face to face at ({x}, {y}), {th} deg, gap {gap} m");
                let boxes = face_to_face(size, size, x, y, th, gap);
                let (labels, sizes) = labels_of(&boxes);
                let seen = observe_touching(&name, &boxes, &labels, &sizes);
                let (pos, ang, sz) = touching_errors(&name, &boxes, &seen);
                assert!(pos <= 0.0015, "{name}: position {pos}");
                assert!(ang <= 1f64.to_radians(), "{name}: heading {ang}");
                assert!(sz <= 0.002, "{name}: size {sz}");
            }
        }
    }
}

/// A box whose corner touches another's long side, turned 30 degrees, and a pair bent by 10
/// degrees whose near corners touch (as a hinged pair bends): both boxes found within 2 mm,
/// 2 degrees and 3 mm (measured at most 0.69 mm, 1.56 degrees, 1.38 mm: the bent pair's box
/// whose side runs into the narrow wedge between them).
#[test]
fn a_corner_against_a_side_is_two_boxes() {
    let size = [0.08, 0.05, 0.05];
    for (name, th_b) in [("corner at 30 deg", 30f64), ("bent 10 deg", 10.0)] {
        let t = th_b.to_radians();
        // b's lowest corner (body (-l/2, -w/2)) on a's +y side, y = 0.025.
        let low = -(size[0] / 2.0 * t.sin() + size[1] / 2.0 * t.cos());
        let cx = -size[0] / 2.0 * t.cos() + size[1] / 2.0 * t.sin();
        let (x, y) = (0.47, 0.025 - low);
        let boxes = vec![(size, [0.45, 0.0, 0.0]), (size, [x, y, t])];
        // The corner at (x + cx, 0.025) lies on a's side.
        assert!((x + cx - 0.45).abs() < 0.04);
        let (labels, sizes) = labels_of(&boxes);
        let seen = observe_touching(name, &boxes, &labels, &sizes);
        let (pos, ang, sz) = touching_errors(name, &boxes, &seen);
        assert!(pos <= 0.002, "{name}: position {pos}");
        assert!(ang <= 2f64.to_radians(), "{name}: heading {ang}");
        assert!(sz <= 0.003, "{name}: size {sz}");
    }
}

/// Boxes of different sizes face to face (8 x 5 and 6 x 4 cm, offset along the contact), and a
/// 7 cm tall box against a 5 cm one: both found, placed at their known heights, within 2 mm,
/// 1.5 degrees and 3 mm (measured at most 0.85 mm, 0.03 degrees, 0.47 mm).
#[test]
fn touching_boxes_of_different_sizes_and_heights_are_two_boxes() {
    let cases = [
        (
            "8x5 against 6x4",
            vec![
                ([0.08, 0.05, 0.05], [0.45, 0.0, 0.0]),
                ([0.06, 0.04, 0.05], [0.46, 0.045, 0.0]),
            ],
        ),
        (
            "7 cm tall against 5 cm",
            face_to_face([0.08, 0.05, 0.07], [0.08, 0.05, 0.05], 0.42, 0.08, 0.0, 0.0),
        ),
        (
            "7 cm tall against 5 cm at 20 deg",
            face_to_face(
                [0.08, 0.05, 0.05],
                [0.08, 0.05, 0.07],
                0.50,
                -0.10,
                20.0,
                0.0,
            ),
        ),
    ];
    for (name, boxes) in cases {
        let (labels, sizes) = labels_of(&boxes);
        let seen = observe_touching(name, &boxes, &labels, &sizes);
        let (pos, ang, sz) = touching_errors(name, &boxes, &seen);
        assert!(pos <= 0.002, "{name}: position {pos}");
        assert!(ang <= 1.5f64.to_radians(), "{name}: heading {ang}");
        assert!(sz <= 0.003, "{name}: size {sz}");
    }
}

/// One 10 x 8 cm box whose size is known is not split, though a small box's rough position
/// (5 x 4 cm) lies on it; without sizes, nothing is split either.
#[test]
fn a_big_box_is_not_split_when_the_sizes_say_it_is_one() {
    let boxes = vec![([0.10, 0.08, 0.05], [0.45, 0.05, 0.3])];
    let labels = vec![[0.44, 0.05], [0.47, 0.06]];
    for sizes in [
        vec![Some([0.10, 0.08, 0.05]), Some([0.05, 0.04, 0.05])],
        vec![None, None],
    ] {
        let seen = observe_touching("one big box", &boxes, &labels, &sizes);
        assert_eq!(seen.len(), 1, "{seen:?}");
        let b = &seen[0];
        assert_eq!(b.id, 0);
        assert!(!b.split);
        assert!((b.footprint.length_m - 0.10).abs() < 0.003, "{b:?}");
        assert!((b.footprint.width_m - 0.08).abs() < 0.003, "{b:?}");
    }
}

/// Frames of one pipeline: `frames[k]` rendered and observed in turn; the boxes of each.
fn observe_frames(
    frames: &[Vec<([f64; 3], [f64; 3])>],
    labels: &[[f64; 2]],
    sizes: &[Option<[f64; 3]>],
) -> Vec<Vec<slp_perception::PerceivedBox>> {
    use slp_perception::{Pipeline, PipelineConfig};
    let s = Scenario::builtin("one-box").unwrap();
    let mut p = Pipeline::new(labels.to_vec(), PipelineConfig::default());
    p.set_sizes(sizes.to_vec());
    p.set_calibration(calibrate(&s));
    let mut frame = GrayFrame::default();
    frames
        .iter()
        .enumerate()
        .map(|(k, boxes)| {
            let scene: Vec<SceneBox> = boxes
                .iter()
                .map(|(size, q)| SceneBox {
                    pose: PlanarPose::new(q[0], q[1], q[2]),
                    size_m: *size,
                    base_z_m: 0.0,
                })
                .collect();
            render(&s, &scene, Some([0.15, 0.30, 0.10]), &mut frame);
            let img = frame_to_image(&frame).unwrap();
            p.observe(&img, k as u64).unwrap().boxes
        })
        .collect()
}

/// A touching pair pushed together (1.5 cm and 6 degrees between frames) is split again from
/// where its boxes were last seen, and keeps its ids (measured at most 0.10 mm, 0.10 degrees,
/// 0.47 mm).
#[test]
fn a_touching_pair_moved_together_keeps_its_ids() {
    let size = [0.08, 0.05, 0.05];
    let frames = [
        face_to_face(size, size, 0.45, 0.0, 0.0, 0.0),
        face_to_face(size, size, 0.46, 0.011, 6.0, 0.0),
        face_to_face(size, size, 0.47, 0.022, 12.0, 0.0),
    ];
    let (labels, sizes) = labels_of(&frames[0]);
    for (k, (boxes, seen)) in frames
        .iter()
        .zip(observe_frames(&frames, &labels, &sizes))
        .enumerate()
    {
        let name = format!("moved pair, frame {k}");
        let (pos, ang, sz) = touching_errors(&name, boxes, &seen);
        assert!(pos <= 0.0015, "{name}: position {pos}");
        assert!(ang <= 1f64.to_radians(), "{name}: heading {ang}");
        assert!(sz <= 0.002, "{name}: size {sz}");
    }
}

/// Without sizes given, two boxes seen apart and then pushed into contact are split with the
/// sizes measured while they were apart (measured at most 0.29 mm, 0.001 degrees, 0.47 mm).
#[test]
fn without_sizes_boxes_seen_apart_are_split_when_they_touch() {
    let size = [0.08, 0.05, 0.05];
    let frames = [
        face_to_face(size, size, 0.45, 0.0, 0.0, 0.03),
        face_to_face(size, size, 0.45, 0.0, 0.0, 0.0),
    ];
    let (labels, _) = labels_of(&frames[0]);
    let seen = observe_frames(&frames, &labels, &[]);
    assert!(seen[0].iter().all(|b| !b.split));
    for (k, (boxes, seen)) in frames.iter().zip(&seen).enumerate() {
        let name = format!("no sizes, frame {k}");
        let (pos, ang, sz) = touching_errors(&name, boxes, seen);
        assert!(pos <= 0.002, "{name}: position {pos}");
        assert!(ang <= 1f64.to_radians(), "{name}: heading {ang}");
        assert!(sz <= 0.003, "{name}: size {sz}");
    }
    assert!(seen[1].iter().all(|b| b.split));
}

/// A 6.2 x 7.0 x 4.5 cm box beside a 12.1 x 8.0 x 6.4 cm one (both at -49.6 degrees), pushed
/// 8 cm along the big one's long side until it overhangs its end, against it: the pair is one
/// blob, and the small box's last sighting lies on bare table, beyond the split's member reach
/// (the geometry of a generated table whose run ended "lost box 0"). Both boxes are found
/// again, within 2 mm, 2 degrees and 3 mm.
#[test]
fn a_box_pushed_along_its_neighbour_past_its_end_is_found_again() {
    // The small box's 7 cm side is its length: across the big box's length.
    let (small, big) = ([0.07, 0.062, 0.045], [0.121, 0.08, 0.064]);
    let th = -0.865f64;
    let (s, c) = th.sin_cos();
    let at = |x: f64, y: f64, turn: f64| [0.4475 + x * c - y * s, 0.02 + x * s + y * c, th + turn];
    let across = std::f64::consts::FRAC_PI_2;
    // In the big box's frame: its +y side at 4.0 cm, the small box's half length 3.5 cm (first
    // seen 1.5 cm off that side).
    let before = vec![(small, at(-0.0096, 0.09, across)), (big, at(0.0, 0.0, 0.0))];
    let after = vec![(small, at(0.0705, 0.075, across)), (big, at(0.0, 0.0, 0.0))];
    let frames = [before, after];
    let (labels, sizes) = labels_of(&frames[0]);
    let seen = observe_frames(&frames, &labels, &sizes);
    for (k, (boxes, seen)) in frames.iter().zip(&seen).enumerate() {
        let name = format!("pushed past the end, frame {k}");
        let (pos, ang, sz) = touching_errors(&name, boxes, seen);
        assert!(pos <= 0.002, "{name}: position {pos}");
        assert!(ang <= 2f64.to_radians(), "{name}: heading {ang}");
        assert!(sz <= 0.003, "{name}: size {sz}");
    }
    assert!(seen[1].iter().all(|b| b.split), "{:?}", seen[1]);
}

/// `s`'s boxes at their starts (and `pusher`), rendered by its camera.
fn frame_at_starts(s: &Scenario, pusher: Option<ScenePusher>) -> GrayFrame {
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
        pusher,
        stamp_ns: 0,
    };
    let mut frame = GrayFrame::default();
    Renderer::new(&s.camera, &s.table, s.seed)
        .unwrap()
        .render(&scene, &mut frame);
    frame
}

/// `s`'s boxes at their starts, rendered by its camera, as an image.
fn render_starts(s: &Scenario) -> image::GrayImage {
    frame_to_image(&frame_at_starts(s, None)).unwrap()
}

/// A pipeline for the lab file `file`, calibrated on `s`'s camera.
fn lab_pipeline(s: &Scenario, file: Vec<FileBox>) -> Pipeline {
    let mut p =
        Pipeline::match_at_first_look(file, MatchConfig::default(), PipelineConfig::default());
    p.set_calibration(calibrate(s));
    p
}

#[test]
fn the_first_look_labels_a_lab_files_boxes_by_size_in_the_files_order() {
    let s = Scenario::builtin("three-boxes").unwrap();
    // The file lists the boxes in the other order and knows no start.
    let order = [2, 0, 1];
    let file = order
        .iter()
        .map(|&i| FileBox {
            size_m: s.boxes[i].size_m,
            start_m: None,
        })
        .collect();
    let mut p = lab_pipeline(&s, file);
    assert!(p.awaits_match());
    let seen = p.observe(&render_starts(&s), 1).unwrap();
    assert!(!p.awaits_match());
    assert_eq!(seen.boxes.len(), 3, "{seen:?}");
    for (b, &i) in seen.boxes.iter().zip(&order) {
        let truth = s.boxes[i].start;
        let err = (b.footprint.pose.x_m - truth.x_m).hypot(b.footprint.pose.y_m - truth.y_m);
        println!(
            "file box {} = scenario box {i}: {:.2} mm off its start",
            b.id,
            err * 1e3
        );
        assert!(
            err < 0.005,
            "file box {} is scenario box {i}: {err} m",
            b.id
        );
    }
    // Later frames follow the labels as with known starts.
    let again = p.observe(&render_starts(&s), 2).unwrap();
    let ids: Vec<usize> = again.boxes.iter().map(|b| b.id).collect();
    assert_eq!(ids, [0, 1, 2]);
}

#[test]
fn two_boxes_of_one_size_are_no_match_until_the_file_gives_a_start() {
    let mut s = Scenario::builtin("three-boxes").unwrap();
    s.boxes[2].size_m = s.boxes[0].size_m;
    let file = |start_of_0: Option<[f64; 2]>| {
        s.boxes
            .iter()
            .enumerate()
            .map(|(i, b)| FileBox {
                size_m: b.size_m,
                start_m: if i == 0 { start_of_0 } else { None },
            })
            .collect()
    };
    let mut p = lab_pipeline(&s, file(None));
    let err = p.observe(&render_starts(&s), 1).unwrap_err();
    println!("{err}");
    assert!(
        matches!(err, PerceptionError::NoMatch(MatchError::Ambiguous { ref boxes, .. }) if *boxes == [0, 2]),
        "{err}"
    );
    assert!(err.to_string().contains("boxes 0 and 2"), "{err}");
    assert!(p.awaits_match(), "tried again on the next frame");
    let start = [s.boxes[0].start.x_m, s.boxes[0].start.y_m];
    let mut p = lab_pipeline(&s, file(Some([start[0] + 0.02, start[1] - 0.01])));
    let seen = p.observe(&render_starts(&s), 1).unwrap();
    let b2 = seen.boxes.iter().find(|b| b.id == 2).unwrap();
    let t2 = s.boxes[2].start;
    assert!((b2.footprint.pose.x_m - t2.x_m).hypot(b2.footprint.pose.y_m - t2.y_m) < 0.005);
}
