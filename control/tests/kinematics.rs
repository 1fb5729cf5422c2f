//! Kinematics and IK against independent truth: a DH product written here from the numbers in
//! lwa3-hardware.md (not from the URDF), finite differences, and FK round trips.
#![allow(clippy::unwrap_used, missing_docs)]

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use proptest::prelude::*;
use slp_control::RobotModel;
use slp_control::kinematics::{ChainFrames, Kinematics};
use slp_hal::JointVec;

fn kin() -> Kinematics {
    Kinematics::new(&RobotModel::lwa3().unwrap())
}

/// Standard DH, T_{i-1,i} = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i), from lwa3-hardware.md:
/// base -> joint 1 0.300 m, joint 2 -> 3 0.328 m, joint 4 -> 5 0.2765 m, joint 6 -> flange
/// 0.237448 m, all a = 0, alpha alternating -pi/2, +pi/2; the pusher 0.12 m beyond the flange
/// along the flange z.
fn dh_pusher(q: &JointVec) -> Isometry3<f64> {
    use std::f64::consts::FRAC_PI_2;
    const D: [f64; 7] = [0.300, 0.0, 0.328, 0.0, 0.2765, 0.0, 0.237448 + 0.12];
    const ALPHA: [f64; 7] = [
        -FRAC_PI_2, FRAC_PI_2, -FRAC_PI_2, FRAC_PI_2, -FRAC_PI_2, FRAC_PI_2, 0.0,
    ];
    let mut t = Isometry3::identity();
    for i in 0..7 {
        t = t
            * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), q[i])
            * Translation3::new(0.0, 0.0, D[i])
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), ALPHA[i]);
    }
    t
}

fn limits_q() -> impl Strategy<Value = JointVec> {
    let lim = [3.1415, 1.97, 3.1415, 1.97, 3.1415, 1.97, 3.1415];
    lim.map(|l| -l..l)
        .prop_map(|a| JointVec::from_column_slice(&a))
}

#[test]
fn zero_pose_stands_straight_up() {
    let k = kin();
    let p = k.pusher_position(&JointVec::zeros());
    let height = 0.300 + 0.328 + 0.2765 + 0.237448 + 0.12;
    assert!((p - Vector3::new(0.0, 0.0, height)).norm() < 1e-12, "{p}");
    // Pointing up: tilt pi.
    assert!((k.tool_tilt_rad(&JointVec::zeros()) - std::f64::consts::PI).abs() < 1e-9);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn fk_matches_independent_dh(q in limits_q()) {
        let k = kin();
        let t = k.pusher_pose(&q);
        let dh = dh_pusher(&q);
        prop_assert!((t.translation.vector - dh.translation.vector).norm() < 1e-12);
        prop_assert!(t.rotation.angle_to(&dh.rotation) < 1e-9);
        let mut frames = ChainFrames::default();
        k.forward(&q, &mut frames);
        prop_assert_eq!(frames.t_world_pusher, t);
        prop_assert_eq!(k.pusher_position(&q), t.translation.vector);
        // Tilt and yaw from the DH tool axes.
        let z = dh.rotation * Vector3::z();
        let x = dh.rotation * Vector3::x();
        prop_assert!((k.tool_tilt_rad(&q) - (-z.z).clamp(-1.0, 1.0).acos()).abs() < 1e-7);
        if x.xy().norm() > 1e-3 {
            let d = k.tool_yaw_rad(&q) - x.y.atan2(x.x);
            prop_assert!(d.sin().abs() < 1e-9);
        }
    }

    #[test]
    fn jacobian_matches_finite_differences(q in limits_q()) {
        let k = kin();
        let j = k.jacobian(&q);
        let jp = k.position_jacobian(&q);
        prop_assert_eq!(j.fixed_rows::<3>(0).into_owned(), jp);
        let h = 1e-6;
        for i in 0..7 {
            let mut qp = q;
            let mut qm = q;
            qp[i] += h;
            qm[i] -= h;
            let (tp, tm) = (k.pusher_pose(&qp), k.pusher_pose(&qm));
            let lin = (tp.translation.vector - tm.translation.vector) / (2.0 * h);
            // World-frame angular velocity: R(q+h) R(q-h)^T = exp([w] 2h).
            let ang = (tp.rotation * tm.rotation.inverse()).scaled_axis() / (2.0 * h);
            prop_assert!((lin - j.fixed_view::<3, 1>(0, i)).norm() < 1e-7, "joint {} lin", i);
            prop_assert!((ang - j.fixed_view::<3, 1>(3, i)).norm() < 1e-7, "joint {} ang", i);
        }
    }

    #[test]
    fn lowest_point_is_the_minimum_over_the_named_points(q in limits_q()) {
        let k = kin();
        let mut f = ChainFrames::default();
        k.forward(&q, &mut f);
        // Joint origins 2..7 (7 is the flange) and the stem ends (z = -0.105 and -0.015 in the
        // pusher frame: a 0.09 m cylinder centred 0.06 m above the sphere centre).
        let mut z = f64::INFINITY;
        for t in &f.t_world_link[1..] {
            z = z.min(t.translation.z);
        }
        for s in [-0.105, -0.015] {
            z = z.min((f.t_world_pusher * nalgebra::Point3::new(0.0, 0.0, s)).z);
        }
        prop_assert!((k.lowest_point_m(&q) - z).abs() < 1e-12);
    }
}
