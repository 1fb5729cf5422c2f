//! The built-in `hinged-chain` (three boxes, two hinges): it loads with its two hinges, its goals
//! respect both (and a goal that bends one link alone past the hinge is refused), and in the
//! simulator a knock on the end box drags the whole chain while both anchors hold.
#![allow(clippy::unwrap_used)]

use slp_control::RobotModel;
use slp_hal::{JointVec, PlanarPose};
use slp_sim::scenario::Scenario;
use slp_sim::{Sim, SimConfig};

#[test]
fn hinged_chain_loads_with_two_hinges_and_consistent_goals() {
    let s = Scenario::builtin("hinged-chain").unwrap();
    assert_eq!(s.name, "hinged-chain");
    assert_eq!(s.boxes.len(), 3);
    assert_eq!(s.hinges.len(), 2);
    assert_eq!(s.hinges[0].boxes, [0, 1]);
    assert_eq!(s.hinges[1].boxes, [1, 2]);
    for h in &s.hinges {
        let [a, b] = h.boxes;
        let (ba, bb) = (&s.boxes[a], &s.boxes[b]);
        assert!(ba.footprint_contains(&ba.start, h.anchor_m));
        let ga = ba
            .goal
            .transform_point(ba.start.inverse_transform_point(h.anchor_m));
        let gb = bb
            .goal
            .transform_point(bb.start.inverse_transform_point(h.anchor_m));
        let gap = (ga[0] - gb[0]).hypot(ga[1] - gb[1]);
        println!("hinge {:?}: goal anchor gap {:.3} mm", h.boxes, gap * 1e3);
        assert!(gap < 0.2e-3, "the file's rounding is 0.1 mm, got {gap} m");
        // The goal bend is inside the free range of the two boxes (+-0.665 rad, see the file).
        let bend = bb.goal.theta_rad - ba.goal.theta_rad;
        assert!(bend.abs() < 0.2, "bend {bend}");
    }
    // Turning the last box alone at its goal breaks the second hinge.
    let file = include_str!("../../assets/scenarios/hinged-chain.toml");
    let text = file.replace(", 0.28]", ", 0.0]");
    assert_ne!(text, file, "box 2's goal heading is 0.28 in the file");
    let err = Scenario::from_toml_str(&text, "bent").unwrap_err();
    assert_eq!(err.field(), Some("box[2].goal"), "{err}");
    // A third hinge naming a box that is not there is refused.
    let text = format!(
        "{}\n[[hinge]]\nboxes = [2, 3]\nanchor = [0.5, 0.12]\n",
        include_str!("../../assets/scenarios/hinged-chain.toml")
    );
    let err = Scenario::from_toml_str(&text, "four").unwrap_err();
    assert_eq!(err.field(), Some("hinge[2].boxes"), "{err}");
}

#[test]
fn a_knock_on_the_end_box_drags_the_chain_and_both_anchors_hold() {
    let sc = Scenario::builtin("hinged-chain").unwrap();
    let model = RobotModel::lwa3()
        .unwrap()
        .with_pusher_radius(sc.pusher.radius_m)
        .unwrap();
    let mut s = Sim::new(&model, &sc, &SimConfig::default(), &JointVec::zeros()).unwrap();
    let arms: Vec<([usize; 2], [f64; 2], [f64; 2])> = sc
        .hinges
        .iter()
        .map(|h| {
            let [a, b] = h.boxes;
            (
                h.boxes,
                sc.boxes[a].start.inverse_transform_point(h.anchor_m),
                sc.boxes[b].start.inverse_transform_point(h.anchor_m),
            )
        })
        .collect();
    let zero = JointVec::zeros();
    for _ in 0..100 {
        s.step(&zero);
    }
    let before: Vec<PlanarPose> = s.box_poses();
    // Box 2 knocked sideways (+y): the chain must follow through both hinges.
    s.set_box_velocity(2, [0.0, 0.5], 0.0);
    let mut worst = 0.0f64;
    for _ in 0..1500 {
        s.step(&zero);
        for (boxes, pa, pb) in &arms {
            let wa = s.box_pose(boxes[0]).transform_point(*pa);
            let wb = s.box_pose(boxes[1]).transform_point(*pb);
            worst = worst.max((wa[0] - wb[0]).hypot(wa[1] - wb[1]));
        }
    }
    let after = s.box_poses();
    let moved: Vec<f64> = before
        .iter()
        .zip(&after)
        .map(|(a, b)| (a.x_m - b.x_m).hypot(a.y_m - b.y_m))
        .collect();
    println!(
        "chain knock: boxes moved {:.1} / {:.1} / {:.1} mm, turned {:.3} / {:.3} / {:.3} rad, worst anchor gap {:.3e} m",
        moved[0] * 1e3,
        moved[1] * 1e3,
        moved[2] * 1e3,
        after[0].theta_rad - before[0].theta_rad,
        after[1].theta_rad - before[1].theta_rad,
        after[2].theta_rad - before[2].theta_rad,
        worst
    );
    assert!(moved[2] > 0.01, "the knocked box hardly moved");
    assert!(
        moved[1] > 1e-3,
        "the middle box was not dragged: {} m",
        moved[1]
    );
    assert!(
        (after[1].theta_rad - before[1].theta_rad).abs() > 1e-3,
        "the middle link did not turn"
    );
    assert!(worst < 1e-3, "an anchor opened by {worst} m");
}
