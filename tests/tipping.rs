//! The tipping guard's depth (`slp::runtime::pushes::tipping_depth_m`, for the planner's
//! `min_push_depth_m`; the mission does not set it, README "Tipping") against the simulator,
//! with the solid box's tilt inertia. The
//! guard's least depth is the tipping limit, at its highest friction, of a box whose supports'
//! leading edge is at three quarters of its half depth, which the simulator's default grid
//! has: a box 2 mm deeper, pushed through the arm at push height on each symmetric support
//! layout, stays upright; a box three quarters as deep tips (so the test can show a tip).
#![allow(clippy::unwrap_used)]

#[path = "common/arm_push.rs"]
mod arm_push;
use arm_push::{APPROACH_M, arm_push};

use slp::runtime::pushes::{TIPPING_FRICTION_BOUND, push_height_m, tipping_depth_m};
use slp_planner::{BoxSize, Edge, shallow_face};
use slp_sim::SimConfig;
use slp_sim::scenario::{Scenario, SupportKind};

const PUSHER_RADIUS_M: f64 = 0.015;

/// The largest tilt (degrees) of a box `depth_m` deep along the push, 10 cm wide and 6 cm
/// tall, at the guard's friction on `support`, pushed 3 cm through the middle of its face.
fn tilt_deg(depth_m: f64, support: SupportKind) -> f64 {
    let mut sc = Scenario::builtin("one-box").unwrap();
    sc.pusher.radius_m = PUSHER_RADIUS_M;
    let b = &mut sc.boxes[0];
    b.size_m = [depth_m, 0.10, 0.06];
    b.mass_kg = 0.4;
    b.friction = TIPPING_FRICTION_BOUND;
    b.support = support;
    b.start = slp_hal::PlanarPose::new(0.45, 0.0, 0.0);
    let cfg = SimConfig {
        tilt_inertia_scale: 1.0,
        ..SimConfig::default()
    };
    let from = [0.45 - 0.5 * depth_m - PUSHER_RADIUS_M - APPROACH_M, 0.0];
    let pushed = arm_push(&sc, &cfg, from, [1.0, 0.0], APPROACH_M + 0.03);
    pushed.max_tilt_rad[0].to_degrees()
}

#[test]
fn a_box_deeper_than_the_guard_stands_and_a_shallower_one_tips() {
    let least = tipping_depth_m(push_height_m(PUSHER_RADIUS_M));
    let deep = least + 0.002;
    for support in [
        SupportKind::Uniform,
        SupportKind::Corners,
        SupportKind::Ring,
    ] {
        let t = tilt_deg(deep, support);
        println!(
            "{support}: {:.1} mm deep, largest tilt {t:.2} deg",
            deep * 1e3
        );
        assert!(t < 3.0, "{support}: a box {deep} m deep tilted {t} deg");
    }
    let shallow = 0.75 * least;
    let t = tilt_deg(shallow, SupportKind::Uniform);
    println!(
        "uniform: {:.1} mm deep, largest tilt {t:.1} deg",
        shallow * 1e3
    );
    assert!(t > 10.0, "a box {shallow} m deep tilted only {t} deg");
}

#[test]
fn the_planner_keeps_off_the_faces_the_guard_names() {
    let least = tipping_depth_m(push_height_m(PUSHER_RADIUS_M));
    // The tipped box: 9.8 x 4.2 cm, pushed on its long face (4.2 cm deep).
    let long = BoxSize::new(0.098, 0.042);
    assert!(shallow_face(Edge::PosY, long, least));
    assert!(shallow_face(Edge::NegY, long, least));
    assert!(!shallow_face(Edge::PosX, long, least));
    // A box with no face deep enough is still pushed on its deepest faces.
    let small = BoxSize::new(0.045, 0.04);
    assert!(!shallow_face(Edge::PosX, small, least));
    assert!(shallow_face(Edge::PosY, small, least));
    let square = BoxSize::new(0.04, 0.04);
    assert!(Edge::ALL.iter().all(|e| !shallow_face(*e, square, least)));
}
