//! The shipped URDF draws the arm it describes: every link has a `<visual>`, each arm link's
//! cylinder has the radius its own inertia implies (`I = m r^2 / 2` about the cylinder's axis)
//! and spans what the kinematics say (a tube from its joint to the next one, a module centred on
//! its joint's axis), and the pusher's visual is its collision sphere and stem. Read with urdf-rs,
//! independently of `RobotModel`.
#![allow(clippy::unwrap_used, missing_docs)]

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

const URDF: &str = include_str!("../../assets/lwa3.urdf");

fn pose(p: &urdf_rs::Pose) -> Isometry3<f64> {
    Translation3::new(p.xyz[0], p.xyz[1], p.xyz[2])
        * UnitQuaternion::from_euler_angles(p.rpy[0], p.rpy[1], p.rpy[2])
}

/// The one visual cylinder of `link`: its radius, its length, its axis and centre in the link
/// frame.
fn cylinder(link: &urdf_rs::Link) -> (f64, f64, Vector3<f64>, Vector3<f64>) {
    let [v] = link.visual.as_slice() else {
        panic!("{}: {} visuals, want 1", link.name, link.visual.len());
    };
    let urdf_rs::Geometry::Cylinder { radius, length } = v.geometry else {
        panic!("{}: {:?} is not a cylinder", link.name, v.geometry);
    };
    let at = pose(&v.origin);
    (
        radius,
        length,
        at.rotation * Vector3::z(),
        at.translation.vector,
    )
}

#[test]
fn every_arm_link_is_drawn_as_the_cylinder_of_its_inertia_and_its_segment() {
    let robot = urdf_rs::read_from_string(URDF).unwrap();
    let link = |name: &str| robot.links.iter().find(|l| l.name == name).unwrap();
    for i in 1..=7 {
        let l = link(&format!("arm_{i}_link"));
        let (r, len, axis, centre) = cylinder(l);
        // The inertia about the cylinder's axis, in the link frame (principal axes are the
        // link's: the tensors are diagonal).
        let inertia = &l.inertial.inertia;
        let diag = Vector3::new(inertia.ixx, inertia.iyy, inertia.izz);
        let i_axis = axis.component_mul(&axis).dot(&diag);
        let implied = (2.0 * i_axis / l.inertial.mass.value).sqrt();
        assert!(
            (r - implied).abs() < 1e-3,
            "arm_{i}_link: radius {r} m, inertia implies {implied} m"
        );
        // The inertia's centre is the cylinder's.
        let com = Vector3::from(l.inertial.origin.xyz.0);
        assert!(
            (centre - com).norm() < 1e-9,
            "arm_{i}_link: visual at {centre:?}, mass at {com:?}"
        );
        let next = robot
            .joints
            .iter()
            .find(|j| j.parent.link == l.name && j.joint_type == urdf_rs::JointType::Revolute);
        match next {
            // A tube: from this joint to the next, along the offset between them.
            Some(j) if i % 2 == 0 => {
                let offset = Vector3::from(j.origin.xyz.0);
                assert!(
                    (len - offset.norm()).abs() < 1e-9,
                    "arm_{i}_link: {len} m long"
                );
                assert!(
                    axis.cross(&offset).norm() < 1e-9,
                    "arm_{i}_link: axis {axis:?}"
                );
                assert!(
                    (centre - offset / 2.0).norm() < 1e-9,
                    "arm_{i}_link: at {centre:?}"
                );
            }
            // A module: about its joint's axis (local z), at the joint.
            _ => {
                assert!(
                    (axis - Vector3::z()).norm() < 1e-9,
                    "arm_{i}_link: axis {axis:?}"
                );
                assert!(
                    centre.xy().norm() < 1e-9,
                    "arm_{i}_link: off the axis at {centre:?}"
                );
            }
        }
    }
    let (_, len, axis, centre) = cylinder(link("base_link"));
    let first = robot
        .joints
        .iter()
        .find(|j| j.name == "arm_1_joint")
        .unwrap();
    let height = first.origin.xyz[2];
    assert!((len - height).abs() < 1e-9 && (axis - Vector3::z()).norm() < 1e-9);
    assert!((centre - Vector3::new(0.0, 0.0, height / 2.0)).norm() < 1e-9);
}

#[test]
fn the_pusher_is_drawn_as_it_collides() {
    let robot = urdf_rs::read_from_string(URDF).unwrap();
    let pusher = robot
        .links
        .iter()
        .find(|l| l.name == "pusher_link")
        .unwrap();
    assert_eq!(pusher.visual.len(), pusher.collision.len());
    for (v, c) in pusher.visual.iter().zip(&pusher.collision) {
        assert_eq!(
            (format!("{:?}", v.geometry), v.origin.xyz.0, v.origin.rpy.0),
            (format!("{:?}", c.geometry), c.origin.xyz.0, c.origin.rpy.0),
        );
    }
    // Every visual names a material the robot defines.
    let defined: Vec<&str> = robot.materials.iter().map(|m| m.name.as_str()).collect();
    for l in &robot.links {
        for v in &l.visual {
            let m = v.material.as_ref().unwrap();
            assert!(defined.contains(&m.name.as_str()), "{}: {}", l.name, m.name);
        }
    }
}
