//! The report pictures: each written for a small synthetic input, read back, checked for its
//! size and for the goal outlines where the mapping puts them; bad inputs are clear errors.
//! The pictures stay in `target/tmp/report_png/` to look at.
#![allow(clippy::unwrap_used)]

use std::path::PathBuf;

use image::GrayImage;
use nalgebra::Vector3;
use slp::cli::plot::box_colour;
use slp::cli::report_png::{
    BoxLearning, BoxPaths, CAMERA_GOAL_COLOUR, CAMERA_OBSERVED_COLOUR, LEARNING_SIZE_PX,
    LearningInput, LearningPoint, PATHS_SIZE_PX, PathsInput, ReportError, paths_axes,
    write_camera_png, write_learning_png, write_paths_png,
};
use slp_hal::{Camera, GrayFrame, PlanarPose};
use slp_planner::PushRecord;
use slp_sim::scenario::Scenario;
use slp_sim::{Scene, SimCamera};

fn out_dir() -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("report_png");
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Box `id` pushed from `start` towards `goal` in `n` pushes, with a first plan and a replan.
fn track(id: usize, size_m: [f64; 2], start: PlanarPose, goal: PlanarPose, n: usize) -> BoxPaths {
    let lerp = |t: f64, wobble: f64| {
        PlanarPose::new(
            start.x_m + t * (goal.x_m - start.x_m) + wobble * (t * 9.0).sin(),
            start.y_m + t * (goal.y_m - start.y_m) + wobble * (t * 7.0).cos() - wobble,
            start.theta_rad + t * (goal.theta_rad - start.theta_rad),
        )
    };
    let observed = (1..=n).map(|k| lerp(k as f64 / n as f64, 0.01)).collect();
    let first: Vec<PlanarPose> = (0..=n).map(|k| lerp(k as f64 / n as f64, 0.0)).collect();
    let replan: Vec<PlanarPose> = (n / 2..=n)
        .map(|k| lerp(k as f64 / n as f64, 0.004))
        .collect();
    BoxPaths {
        id,
        size_m,
        start,
        goal,
        observed,
        planned: vec![first, replan],
    }
}

fn paths_input() -> PathsInput {
    PathsInput {
        table_m: [0.2, 0.7, -0.35, 0.35],
        boxes: vec![
            track(
                0,
                [0.10, 0.06],
                PlanarPose::new(0.38, -0.15, 0.30),
                PlanarPose::new(0.50, 0.10, -0.40),
                8,
            ),
            track(
                1,
                [0.08, 0.08],
                PlanarPose::new(0.55, -0.02, 0.0),
                PlanarPose::new(0.40, 0.24, 0.0),
                5,
            ),
            track(
                2,
                [0.12, 0.05],
                PlanarPose::new(0.48, 0.22, 0.60),
                PlanarPose::new(0.40, -0.16, 1.00),
                11,
            ),
        ],
    }
}

fn corners(pose: &PlanarPose, l: f64, b: f64) -> [[f64; 2]; 4] {
    [
        [l / 2.0, b / 2.0],
        [-l / 2.0, b / 2.0],
        [-l / 2.0, -b / 2.0],
        [l / 2.0, -b / 2.0],
    ]
    .map(|p| pose.transform_point(p))
}

/// Whether some pixel within `r` of `p` has colour `c`.
fn has_colour_near(img: &image::RgbImage, p: [f64; 2], r: i64, c: [u8; 3]) -> bool {
    let (x0, y0) = (p[0].round() as i64, p[1].round() as i64);
    (-r..=r).any(|dy| {
        (-r..=r).any(|dx| {
            let (x, y) = (x0 + dx, y0 + dy);
            x >= 0
                && y >= 0
                && x < i64::from(img.width())
                && y < i64::from(img.height())
                && img.get_pixel(x as u32, y as u32).0 == c
        })
    })
}

#[test]
fn paths_picture_has_the_goal_outlines_where_the_mapping_says() {
    let input = paths_input();
    let path = out_dir().join("paths.png");
    write_paths_png(&path, &input).unwrap();
    let img = image::open(&path).unwrap().to_rgb8();
    assert_eq!([img.width(), img.height()], PATHS_SIZE_PX);
    let ax = paths_axes(&input).unwrap();
    // Equal scales, the table inside the plot area.
    let a = ax.to_px([0.2, -0.35]);
    let b = ax.to_px([0.7, 0.35]);
    assert!(((b[0] - a[0]) / 0.5 - (a[1] - b[1]) / 0.7).abs() < 1e-6);
    assert!(a[0] >= ax.area.x0 as f64 && b[0] <= ax.area.x1 as f64);
    assert!(b[1] >= ax.area.y0 as f64 && a[1] <= ax.area.y1 as f64);
    // Box 1's goal (square, far from the others): its corners are inked in its colour (the
    // dash pattern starts at each corner).
    let goal = input.boxes[1].goal;
    for c in corners(&goal, 0.08, 0.08) {
        let p = ax.to_px(c);
        assert!(
            has_colour_near(&img, p, 1, box_colour(1)),
            "corner {c:?} at {p:?}"
        );
    }
    // Box 0's start outline (thin, solid): its corners too.
    for c in corners(&input.boxes[0].start, 0.10, 0.06) {
        let p = ax.to_px(c);
        assert!(
            has_colour_near(&img, p, 1, box_colour(0)),
            "corner {c:?} at {p:?}"
        );
    }
    // Off the boxes, the table is just the table.
    let p = ax.to_px([0.65, -0.30]);
    assert!(!(0..3).any(|id| has_colour_near(&img, p, 3, box_colour(id))));
}

fn learning_input() -> LearningInput {
    let rec = |push: usize, c: f64, std: Option<f64>, e: f64| PushRecord {
        push,
        alpha1: None,
        alpha2: None,
        c_m: c,
        c_std_m: std,
        prediction_error_m: e,
        prediction_error_rad: 3.0 * e,
        mu: None,
        mu_log_std: None,
    };
    LearningInput {
        boxes: vec![
            BoxLearning {
                id: 0,
                points: (1..=8)
                    .map(|k| {
                        let t = k as f64;
                        LearningPoint::from(&rec(
                            k,
                            0.04 + 0.01 / t,
                            Some(0.012 / t.sqrt()),
                            0.02 / t,
                        ))
                    })
                    .collect(),
            },
            BoxLearning {
                id: 1,
                points: (1..=5)
                    .map(|k| {
                        let t = k as f64;
                        LearningPoint::from(&rec(k, 0.03 - 0.004 / t, None, 0.012 / t + 0.001))
                    })
                    .collect(),
            },
            BoxLearning {
                id: 2,
                points: vec![],
            },
        ],
    }
}

#[test]
fn learning_picture_is_written() {
    let path = out_dir().join("learning.png");
    write_learning_png(&path, &learning_input()).unwrap();
    let img = image::open(&path).unwrap().to_rgb8();
    assert_eq!([img.width(), img.height()], LEARNING_SIZE_PX);
    for id in [0, 1] {
        let n = img.pixels().filter(|p| p.0 == box_colour(id)).count();
        assert!(n > 200, "box {id}: {n} pixels");
    }
}

/// An estimator that learns the friction (the load-shifted Coulomb model): the first panel
/// shows `mu` instead of its per-push equivalent `c`, which may be absent (NaN) on a push that
/// would tip the box; a non-finite `mu` is an error naming the push.
#[test]
fn learning_picture_shows_the_friction_of_an_estimator_that_learns_it() {
    let point = |push: usize, c: f64, mu: f64| LearningPoint {
        push,
        c_m: c,
        c_std_m: None,
        error_m: 0.002 / push as f64,
        error_rad: 0.01 / push as f64,
        mu: Some((mu, 0.3 / push as f64)),
    };
    let input = |points| LearningInput {
        boxes: vec![BoxLearning { id: 0, points }],
    };
    let good = input(vec![
        point(1, 0.03, 0.3),
        point(2, f64::NAN, 0.26),
        point(3, 0.031, 0.25),
    ]);
    let path = out_dir().join("learning-friction.png");
    write_learning_png(&path, &good).unwrap();
    let img = image::open(&path).unwrap().to_rgb8();
    assert!(img.pixels().filter(|p| p.0 == box_colour(0)).count() > 200);
    let bad = input(vec![point(1, 0.03, 0.3), point(2, 0.03, f64::INFINITY)]);
    let e = write_learning_png(&out_dir().join("x-friction.png"), &bad).unwrap_err();
    assert!(e.to_string().contains("box 0 push 2"), "{e}");
}

/// A straight-down pinhole written here, independent of the simulator's camera: 600 px per
/// metre at the table top, image centre over (0.45, 0), image u along world -y, v along -x.
fn pinhole(p: [f64; 3]) -> Option<[f64; 2]> {
    let f = 600.0 * 1.2;
    let depth = 1.2 - p[2];
    (depth > 0.0).then(|| [320.0 - f * p[1] / depth, 240.0 - f * (p[0] - 0.45) / depth])
}

#[test]
fn camera_picture_has_the_goal_outlines_where_they_project() {
    let frame = GrayImage::from_fn(640, 480, |x, y| image::Luma([(60 + (x + y) % 40) as u8]));
    let size = [0.08, 0.06, 0.05];
    let goal = PlanarPose::new(0.50, 0.12, 0.4);
    let seen = PlanarPose::new(0.38, -0.15, -0.2);
    let path = out_dir().join("camera-synthetic.png");
    write_camera_png(&path, &frame, &pinhole, &[(seen, size)], &[(goal, size)]).unwrap();
    let img = image::open(&path).unwrap().to_rgb8();
    assert_eq!([img.width(), img.height()], [640, 480]);
    let c = corners(&goal, size[0], size[1]);
    for k in 0..4 {
        // Corners and edge midpoints of the top face, at z = h.
        let mid = [
            0.5 * (c[k][0] + c[(k + 1) % 4][0]),
            0.5 * (c[k][1] + c[(k + 1) % 4][1]),
        ];
        for w in [c[k], mid] {
            let p = pinhole([w[0], w[1], size[2]]).unwrap();
            let px = img.get_pixel(p[0].round() as u32, p[1].round() as u32).0;
            assert_eq!(px, CAMERA_GOAL_COLOUR, "{w:?} -> {p:?}");
        }
    }
    // The bottom face is not what is drawn: 5 cm lower lands about 25 px off at this scale.
    let p = pinhole([c[0][0], c[0][1], 0.0]).unwrap();
    let top = pinhole([c[0][0], c[0][1], size[2]]).unwrap();
    assert!((p[0] - top[0]).hypot(p[1] - top[1]) > 1.0);
    let seen_c = corners(&seen, size[0], size[1]);
    let p = pinhole([seen_c[2][0], seen_c[2][1], size[2]]).unwrap();
    assert_eq!(
        img.get_pixel(p[0].round() as u32, p[1].round() as u32).0,
        CAMERA_OBSERVED_COLOUR
    );
}

/// The simulator's own camera on the three-boxes scenario: the picture to look at (Fig. 8).
#[test]
fn camera_picture_of_the_simulated_scene() {
    let s = Scenario::builtin("three-boxes").unwrap();
    let mut cam = SimCamera::for_scenario(&s).unwrap();
    // The boxes part of the way to their goals.
    let observed: Vec<(PlanarPose, [f64; 3])> = s
        .boxes
        .iter()
        .map(|b| {
            let t = 0.35;
            let p = PlanarPose::new(
                b.start.x_m + t * (b.goal.x_m - b.start.x_m),
                b.start.y_m + t * (b.goal.y_m - b.start.y_m),
                b.start.theta_rad + t * (b.goal.theta_rad - b.start.theta_rad),
            );
            (p, b.size_m)
        })
        .collect();
    cam.set_scene(Scene {
        boxes: observed
            .iter()
            .map(|(pose, size_m)| slp_sim::camera::SceneBox {
                pose: *pose,
                size_m: *size_m,
                base_z_m: 0.0,
            })
            .collect(),
        pusher: None,
        stamp_ns: 0,
    });
    let info = cam.info();
    let mut frame = GrayFrame {
        width_px: info.width_px,
        height_px: info.height_px,
        stamp_ns: 0,
        pixels: vec![0; (info.width_px * info.height_px) as usize],
    };
    cam.capture(&mut frame).unwrap();
    let img = GrayImage::from_raw(frame.width_px, frame.height_px, frame.pixels).unwrap();
    let model = *cam.model();
    let project = move |p: [f64; 3]| model.project(&Vector3::new(p[0], p[1], p[2]));
    let goals: Vec<(PlanarPose, [f64; 3])> = s.boxes.iter().map(|b| (b.goal, b.size_m)).collect();
    let path = out_dir().join("camera-three-boxes.png");
    write_camera_png(&path, &img, &project, &observed, &goals).unwrap();
    let back = image::open(&path).unwrap().to_rgb8();
    assert_eq!([back.width(), back.height()], [640, 480]);
    for (g, size) in &goals {
        let c = corners(g, size[0], size[1]);
        let p = project([c[1][0], c[1][1], size[2]]).unwrap();
        assert!(has_colour_near(&back, p, 1, CAMERA_GOAL_COLOUR), "{p:?}");
    }
}

#[test]
fn empty_and_nan_inputs_are_clear_errors() {
    let dir = out_dir();
    let no_boxes = PathsInput {
        table_m: [0.2, 0.7, -0.35, 0.35],
        boxes: vec![],
    };
    let e = write_paths_png(&dir.join("x.png"), &no_boxes).unwrap_err();
    assert!(matches!(e, ReportError::Empty { .. }), "{e}");
    assert!(e.to_string().contains("no boxes"), "{e}");

    let mut nan = paths_input();
    nan.boxes[2].observed[3].y_m = f64::NAN;
    let e = write_paths_png(&dir.join("x.png"), &nan).unwrap_err();
    assert_eq!(e.to_string(), "paths: box 2 observed pose 3 is not finite");

    let mut bad_table = paths_input();
    bad_table.table_m = [0.7, 0.2, -0.35, 0.35];
    let e = write_paths_png(&dir.join("x.png"), &bad_table).unwrap_err();
    assert!(matches!(e, ReportError::BadTable { .. }), "{e}");
    let mut inf_table = paths_input();
    inf_table.table_m[3] = f64::INFINITY;
    assert!(write_paths_png(&dir.join("x.png"), &inf_table).is_err());

    let empty = LearningInput {
        boxes: vec![BoxLearning {
            id: 0,
            points: vec![],
        }],
    };
    let e = write_learning_png(&dir.join("x.png"), &empty).unwrap_err();
    assert!(matches!(e, ReportError::Empty { .. }), "{e}");
    let mut nan = learning_input();
    nan.boxes[0].points[2].c_std_m = Some(f64::NAN);
    let e = write_learning_png(&dir.join("x.png"), &nan).unwrap_err();
    assert!(e.to_string().contains("box 0 push 3"), "{e}");

    let frame = GrayImage::new(0, 0);
    let e = write_camera_png(&dir.join("x.png"), &frame, &pinhole, &[], &[]).unwrap_err();
    assert!(matches!(e, ReportError::Empty { .. }), "{e}");
    let frame = GrayImage::new(64, 48);
    let nan_box = [(PlanarPose::new(f64::NAN, 0.0, 0.0), [0.1, 0.1, 0.1])];
    let e = write_camera_png(&dir.join("x.png"), &frame, &pinhole, &[], &nan_box).unwrap_err();
    assert_eq!(e.to_string(), "camera: goal 0 pose is not finite");
    // A projection that sees nothing draws nothing, without an error.
    write_camera_png(&dir.join("x.png"), &frame, &|_| None, &nan_box[..0], &[]).unwrap();
    // An unwritable path is an error naming it.
    let e = write_camera_png(
        &dir.join("no-such-dir").join("x.png"),
        &frame,
        &pinhole,
        &[],
        &[],
    )
    .unwrap_err();
    assert!(e.to_string().contains("no-such-dir"), "{e}");
    let _ = std::fs::remove_file(dir.join("x.png"));
}
