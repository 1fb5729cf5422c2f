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
    // Uniform over the model's limits (the ones in lwa3-hardware.md).
    prop::array::uniform7(0.0f64..1.0).prop_map(|u| {
        let lim = RobotModel::lwa3().unwrap().limits;
        JointVec::from_fn(|i, _| {
            lim.pos_min_rad[i] + u[i] * (lim.pos_max_rad[i] - lim.pos_min_rad[i])
        })
    })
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

// ---------------------------------------------------------------------------------------------
// Inverse kinematics

use slp_control::ik::{IkConfig, IkError, IkSolution, IkSolver, IkTarget};

fn solver() -> IkSolver {
    IkSolver::new(kin(), IkConfig::default())
}

/// Tiny deterministic generator for in-test rejection sampling.
struct Rng(u64);
impl Rng {
    fn unit(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// A joint position within the limits whose pose meets every IK constraint (tool in the cone,
/// links above the table, pusher above the table and outside the base column), by rejection.
fn valid_q(s: &IkSolver, seed: u64) -> JointVec {
    let mut rng = Rng(seed);
    let lim = *s.kinematics().limits();
    loop {
        let q = JointVec::from_fn(|i, _| {
            lim.pos_min_rad[i] + rng.unit() * (lim.pos_max_rad[i] - lim.pos_min_rad[i])
        });
        let p = s.kinematics().pusher_position(&q);
        let sol = IkSolution {
            q,
            position_error_m: 0.0,
            tilt_rad: 0.0,
            iterations: 0,
            converged: true,
        };
        if s.validate(&IkTarget::at(p), &sol).is_ok() {
            return q;
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn global_ik_round_trips_valid_poses(seed in any::<u64>(), with_hint in any::<bool>()) {
        let s = solver();
        let q = valid_q(&s, seed);
        let p = s.kinematics().pusher_position(&q);
        let target = IkTarget::at(p);
        // With a hint near the truth, and cold.
        let hint = with_hint.then(|| q.map(|v| v * 0.9));
        let sol = s.solve_global(&target, hint.as_ref()).unwrap();
        let back = s.kinematics().pusher_position(&sol.q);
        prop_assert!((back - p).norm() < 1e-5, "{} vs {}", back, p);
        prop_assert!(sol.converged);
        prop_assert!(s.validate(&target, &sol).is_ok(), "{:?}", s.validate(&target, &sol));
        prop_assert!(s.kinematics().limits().contains(&sol.q));
        prop_assert!(sol.tilt_rad <= s.config().tilt_cone_rad);
        prop_assert!(s.kinematics().lowest_point_m(&sol.q) >= 0.03);
    }

    #[test]
    fn joint_velocity_reproduces_the_cartesian_velocity(
        seed in any::<u64>(),
        v in prop::array::uniform3(-0.5f64..0.5),
    ) {
        let s = solver();
        let q = valid_q(&s, seed);
        let v = Vector3::from(v);
        let qd = s.joint_velocity(&q, &v);
        let j = s.kinematics().position_jacobian(&q);
        // Valid poses are far enough from singular that the damping is off.
        prop_assert!((j * qd - v).norm() < 1e-9 * (1.0 + v.norm()), "{}", j * qd - v);
    }
}

#[test]
fn local_tracking_converges_within_three_iterations_per_tick() {
    let s = solver();
    // Lines at push height and above it, across the front, diagonally and past the base's side.
    let lines = [
        ([0.45, -0.20, 0.02], [0.45, 0.20, 0.02]),
        ([0.30, 0.10, 0.02], [0.60, -0.15, 0.02]),
        ([0.10, 0.40, 0.15], [-0.30, 0.35, 0.15]),
        ([0.50, 0.00, 0.02], [0.50, 0.00, 0.20]),
    ];
    for (a, b) in lines {
        let (a, b) = (Vector3::from(a), Vector3::from(b));
        let mut q = s.solve_global(&IkTarget::at(a), None).unwrap().q;
        let ticks = ((b - a).norm() / 1e-3).ceil() as usize;
        let mut worst = 0;
        for k in 1..=ticks {
            let p = a + (b - a) * (k as f64 / ticks as f64);
            let target = IkTarget {
                position_m: p,
                yaw_rad: Some(0.0),
            };
            let sol = s.solve_local(&target, &q, 3);
            assert!(
                sol.converged && sol.iterations <= 3,
                "tick {k} of {a} -> {b}: {sol:?}"
            );
            worst = worst.max(sol.iterations);
            q = sol.q;
            assert!(s.kinematics().limits().contains(&q));
        }
        // The tracker keeps the tool as low as a cold solve at the end point would.
        let tilt = s.kinematics().tool_tilt_rad(&q);
        let best = s.solve_global(&IkTarget::at(b), None).unwrap().tilt_rad;
        assert!(
            tilt <= best + 0.02,
            "{a} -> {b}: tilt {tilt}, cold solve {best}"
        );
        println!("{a} -> {b}: {ticks} ticks, at most {worst} iterations, final tilt {tilt:.3}");
    }
}

#[test]
fn local_solve_holds_still_on_a_reached_target() {
    let s = solver();
    let t = IkTarget::at(Vector3::new(0.4, 0.1, 0.02));
    let sol = s.solve_global(&t, None).unwrap();
    let again = s.solve_local(&t, &sol.q, 3);
    assert_eq!(again.iterations, 0);
    assert_eq!(again.q, sol.q);
}

fn reason_of(e: IkError) -> &'static str {
    match e {
        IkError::Unreachable { reason, .. } => reason,
        other => panic!("expected Unreachable, got {other:?}"),
    }
}

#[test]
fn unreachable_targets_name_their_reason() {
    let s = solver();
    let far = s
        .solve_global(&IkTarget::at(Vector3::new(1.5, 0.0, 0.3)), None)
        .unwrap_err();
    assert_eq!(reason_of(far), "out of reach");
    assert!(far.to_string().contains("out of reach"), "{far}");
    let under = s
        .solve_global(&IkTarget::at(Vector3::new(0.4, 0.0, -0.05)), None)
        .unwrap_err();
    assert_eq!(reason_of(under), "pusher below the table");
    let column = s
        .solve_global(&IkTarget::at(Vector3::new(0.02, 0.01, 0.1)), None)
        .unwrap_err();
    assert_eq!(reason_of(column), "inside the base column");
    // Within the bound but too far out to keep the tool in the cone.
    let wide = s
        .solve_global(&IkTarget::at(Vector3::new(0.9, 0.0, 0.02)), None)
        .unwrap_err();
    let r = reason_of(wide);
    assert!(
        [
            "out of reach",
            "tilt outside the cone",
            "link below the table"
        ]
        .contains(&r),
        "{r}"
    );
    println!("(0.9, 0, 0.02): {wide}");
}

#[test]
fn non_finite_inputs_are_errors_not_panics() {
    let s = solver();
    let nan = IkTarget::at(Vector3::new(f64::NAN, 0.0, 0.1));
    assert_eq!(s.solve_global(&nan, None), Err(IkError::NotFinite));
    let yaw_inf = IkTarget {
        position_m: Vector3::new(0.4, 0.0, 0.1),
        yaw_rad: Some(f64::INFINITY),
    };
    assert_eq!(s.solve_global(&yaw_inf, None), Err(IkError::NotFinite));
    let seed = JointVec::repeat(f64::NAN);
    let sol = s.solve_local(&nan, &seed, 3);
    assert!(!sol.converged);
    assert!(s.kinematics().limits().contains(&sol.q));
    let hint = JointVec::repeat(f64::NAN);
    let ok_target = IkTarget::at(Vector3::new(0.4, 0.0, 0.1));
    assert_eq!(
        s.solve_global(&ok_target, Some(&hint)),
        Err(IkError::NotFinite)
    );
    // A NaN seed with a finite target still solves from the mid-range.
    let sol = s.solve_local(&ok_target, &seed, 50);
    assert!(sol.q.iter().all(|v| v.is_finite()));
    assert!(s.validate(&nan, &sol).is_err());
    let qd = s.joint_velocity(&seed, &Vector3::new(0.1, 0.0, 0.0));
    assert!(qd.iter().all(|v| v.is_finite()));
}

#[test]
fn validate_names_the_failed_constraint() {
    let s = solver();
    let q0 = JointVec::zeros(); // straight up: tilt pi
    let p = s.kinematics().pusher_position(&q0);
    let sol = IkSolution {
        q: q0,
        position_error_m: 0.0,
        tilt_rad: 0.0,
        iterations: 0,
        converged: true,
    };
    let e = s.validate(&IkTarget::at(p), &sol).unwrap_err();
    assert!(
        matches!(
            e,
            IkError::Violated {
                constraint: "tilt outside the cone",
                ..
            }
        ),
        "{e}"
    );
    let e = s
        .validate(&IkTarget::at(p + Vector3::new(0.0, 0.0, 1e-3)), &sol)
        .unwrap_err();
    assert!(
        matches!(
            e,
            IkError::Violated {
                constraint: "position error",
                ..
            }
        ),
        "{e}"
    );
    let mut out = sol;
    out.q[1] = 2.5;
    let e = s.validate(&IkTarget::at(p), &out).unwrap_err();
    assert!(
        matches!(
            e,
            IkError::Violated {
                constraint: "joint limits",
                ..
            }
        ),
        "{e}"
    );
}

#[test]
fn solves_are_deterministic() {
    let s = solver();
    let t = IkTarget {
        position_m: Vector3::new(0.35, -0.25, 0.02),
        yaw_rad: Some(0.7),
    };
    let a = s.solve_global(&t, None).unwrap();
    let b = solver().solve_global(&t, None).unwrap();
    assert_eq!(a.q.map(f64::to_bits), b.q.map(f64::to_bits));
    let seed = a.q.map(|v| v + 0.01);
    let la = s.solve_local(&t, &seed, 3);
    let lb = s.solve_local(&t, &seed, 3);
    assert_eq!(la.q.map(f64::to_bits), lb.q.map(f64::to_bits));
}

#[test]
fn yaw_preference_is_followed_when_free() {
    let s = solver();
    for yaw in [-2.0, 0.0, 1.0, 3.0] {
        let t = IkTarget {
            position_m: Vector3::new(0.4, 0.1, 0.02),
            yaw_rad: Some(yaw),
        };
        let sol = s.solve_global(&t, None).unwrap();
        let got = s.kinematics().tool_yaw_rad(&sol.q);
        assert!(
            (got - yaw).sin().abs() < 0.05 && (got - yaw).cos() > 0.0,
            "{yaw} -> {got}"
        );
    }
}

/// The reachable radii at a height along a heading, sampled every 5 mm out to 1 m: (min, max,
/// number of gaps between them).
fn reach_along(s: &IkSolver, z: f64, heading: f64) -> (f64, f64, usize) {
    let mut first = None;
    let mut last = 0.0;
    let mut gaps = 0;
    let mut prev_ok = false;
    for k in 0..=200 {
        let r = k as f64 * 0.005;
        let p = Vector3::new(r * heading.cos(), r * heading.sin(), z);
        let ok = s.solve_global(&IkTarget::at(p), None).is_ok();
        if ok {
            if first.is_none() {
                first = Some(r);
            } else if !prev_ok {
                gaps += 1;
            }
            last = r;
        }
        prev_ok = ok;
    }
    (first.unwrap_or(f64::NAN), last, gaps)
}

#[test]
fn reach_at_push_height_and_above() {
    let headings = [0.0, 45.0, 90.0, 135.0, 180.0, -90.0f64];
    for (cone_deg, z) in [(45.0, 0.02), (45.0, 0.15), (10.0, 0.02), (30.0, 0.02)] {
        let cfg = IkConfig {
            tilt_cone_rad: f64::to_radians(cone_deg),
            ..IkConfig::default()
        };
        let s = IkSolver::new(kin(), cfg);
        let mut lo = f64::INFINITY;
        let mut hi = 0.0f64;
        for h in headings {
            let (a, b, gaps) = reach_along(&s, z, h.to_radians());
            println!("cone {cone_deg} deg, z {z} m, heading {h}: {a:.3} .. {b:.3} m, {gaps} gaps");
            lo = lo.min(a);
            hi = hi.max(b);
            if cone_deg == 45.0 {
                // The pushing workspace the planner assumes.
                assert!(
                    a <= 0.25 && b >= 0.70 && gaps == 0,
                    "heading {h}: {a} .. {b}, {gaps}"
                );
            }
        }
        println!("cone {cone_deg} deg, z {z} m: {lo:.3} .. {hi:.3} m");
    }
}
