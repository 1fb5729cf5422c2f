//! Invariants of the Coulomb model on random inputs, and the straight-line push integrated over
//! time against kinematic truths.

use proptest::prelude::*;
use slp_hal::PlanarPose;
use slp_planner::{
    BoxSize, ContactMode, CoulombPatch, Edge, Push, PusherMotion, QuasiStatic, Twist, simulate,
};

proptest! {
    /// Friction never exceeds mu N, always dissipates, is finite, and does not depend on the
    /// twist's magnitude; the same holds for the simulator's 4 x 4 support points.
    #[test]
    fn friction_is_bounded_dissipative_and_homogeneous(
        l in 0.02f64..0.2, w in 0.02f64..0.2,
        vx in -0.1f64..0.1, vy in -0.1f64..0.1, om in -3.0f64..3.0, k in 0.01f64..100.0,
    ) {
        for patch in [
            CoulombPatch::uniform(l, w, 0.6, 3.0).unwrap(),
            CoulombPatch::grid(l, w, 4, 0.6, 3.0).unwrap(),
        ] {
            let tw = Twist::new(vx, vy, om);
            let f = patch.friction(&tw).unwrap();
            prop_assert!(f.fx_n.is_finite() && f.fy_n.is_finite() && f.m_nm.is_finite());
            prop_assert!(f.fx_n.hypot(f.fy_n) <= 0.6 * 3.0 * (1.0 + 1e-12));
            let power = f.fx_n * vx + f.fy_n * vy + f.m_nm * om;
            prop_assert!(power <= 1e-15);
            let g = patch.friction(&tw.scaled(k)).unwrap();
            let scale = 0.6 * 3.0 * (1.0 + l.hypot(w));
            prop_assert!((f.fx_n - g.fx_n).abs() < 1e-9 * scale);
            prop_assert!((f.fy_n - g.fy_n).abs() < 1e-9 * scale);
            prop_assert!((f.m_nm - g.m_nm).abs() < 1e-9 * scale);
        }
    }

    /// Maximum dissipation: among twists, the actual friction load is the one that dissipates
    /// most for its own twist (the principle the limit surface rests on), checked against the
    /// load of a different twist.
    #[test]
    fn friction_load_maximises_dissipation(
        vx in -0.1f64..0.1, vy in -0.1f64..0.1, om in -3.0f64..3.0,
        ux in -0.1f64..0.1, uy in -0.1f64..0.1, on in -3.0f64..3.0,
    ) {
        let patch = CoulombPatch::uniform(0.1, 0.06, 0.5, 1.0).unwrap();
        let t = Twist::new(vx, vy, om);
        let f = patch.friction(&t).unwrap();
        let g = patch.friction(&Twist::new(ux, uy, on)).unwrap();
        let own = -(f.fx_n * vx + f.fy_n * vy + f.m_nm * om);
        let other = -(g.fx_n * vx + g.fy_n * vy + g.m_nm * om);
        prop_assert!(own >= other - 1e-12);
    }
}

fn straight(offset_m: f64, velocity_m_s: [f64; 2], mu_pusher: f64) -> Push {
    straight_r(offset_m, velocity_m_s, mu_pusher, 0.01)
}

fn straight_r(offset_m: f64, velocity_m_s: [f64; 2], mu_pusher: f64, radius_m: f64) -> Push {
    Push {
        start: PlanarPose::new(0.2, 0.1, 0.3),
        size: BoxSize::new(0.08, 0.06),
        edge: Edge::NegY,
        offset_m,
        motion: PusherMotion::WorldStraight {
            velocity_m_s,
            mu_pusher,
        },
        duration_s: 5.0,
        pusher_radius_m: radius_m,
    }
}

/// Push direction along the box's +y axis in the world (the NegY face's normal).
fn normal_world(theta: f64) -> [f64; 2] {
    [-theta.sin(), theta.cos()]
}

#[test]
fn central_straight_push_translates_by_the_pusher_travel() {
    let patch = CoulombPatch::uniform(0.08, 0.06, 0.5, 2.0).unwrap();
    let n = normal_world(0.3);
    let push = straight(0.0, [0.01 * n[0], 0.01 * n[1]], 0.2);
    let out = simulate(&patch, &push).unwrap();
    assert!((out.pose.x_m - (0.2 + 0.05 * n[0])).abs() < 1e-9);
    assert!((out.pose.y_m - (0.1 + 0.05 * n[1])).abs() < 1e-9);
    assert!((out.pose.theta_rad - 0.3).abs() < 1e-9);
    assert!((out.mean_force_n - 1.0).abs() < 1e-9, "mu m g");
}

/// With enough pusher friction the contact sticks: for a point pusher the box's initial push
/// point ends where the pusher ends, i.e. the box turns about the pusher. (A sphere rolls on
/// the turning face, so its contact moves by `r dtheta` along the face.)
#[test]
fn sticking_straight_push_carries_the_push_point_with_the_pusher() {
    let patch = CoulombPatch::uniform(0.08, 0.06, 0.5, 2.0).unwrap();
    let n = normal_world(0.3);
    let push = straight_r(0.02, [0.01 * n[0], 0.01 * n[1]], 5.0, 0.0);
    let c0 = Edge::NegY.contact_point(push.size, 0.02);
    let sol = patch
        .solve_contact(&slp_planner::Contact {
            point_m: c0,
            normal: [0.0, 1.0],
            pusher_velocity_m_s: [0.0, 0.01],
            mu_pusher: 5.0,
        })
        .unwrap();
    assert_eq!(sol.mode, ContactMode::Sticking);
    let out = simulate(&patch, &push).unwrap();
    let c_end = out.pose.transform_point(c0);
    let start_c = push.start.transform_point(c0);
    let q_end = [start_c[0] + 0.05 * n[0], start_c[1] + 0.05 * n[1]];
    assert!(
        (c_end[0] - q_end[0]).hypot(c_end[1] - q_end[1]) < 2e-4,
        "{c_end:?} {q_end:?}"
    );
    assert!(
        out.pose.theta_rad > 0.3 + 0.1,
        "an off-centre push turns the box"
    );
}

/// With little pusher friction the pusher slides along the face (the push point moves in the
/// box), the box still turns, and the pusher stays on the face through the whole push (its
/// centre ends one radius from the face line). (The rotation is not monotone in the pusher
/// friction: measured 1.05, 1.09 and 1.07 rad for mu_p = 5, 0.1 and 0.)
#[test]
fn sliding_straight_push_keeps_contact() {
    let patch = CoulombPatch::uniform(0.08, 0.06, 0.5, 2.0).unwrap();
    let n = normal_world(0.3);
    let v = [0.01 * n[0], 0.01 * n[1]];
    let stick = simulate(&patch, &straight(0.02, v, 5.0)).unwrap();
    let slide = simulate(&patch, &straight(0.02, v, 0.1)).unwrap();
    let none = simulate(&patch, &straight(0.02, v, 0.0)).unwrap();
    for o in [stick, slide, none] {
        assert!(o.pose.theta_rad > 0.3 + 0.5, "{o:?}");
    }
    assert!((slide.pose.theta_rad - stick.pose.theta_rad).abs() > 1e-3);
    // The pusher centre at the end, in the box frame: one radius outside the NegY face.
    let push = straight(0.02, v, 0.1);
    let c0 = push
        .start
        .transform_point(Edge::NegY.contact_point(push.size, 0.02));
    let q = [
        c0[0] - 0.01 * n[0] + 0.05 * v[0] / 0.01,
        c0[1] - 0.01 * n[1] + 0.05 * v[1] / 0.01,
    ];
    let qb = slide.pose.inverse_transform_point(q);
    assert!((qb[1] - (-0.03 - 0.01)).abs() < 1e-6, "{qb:?}");
    // The pusher slid along the face (towards the middle, as the box turns under it).
    assert!(qb[0] < 0.02 - 1e-3, "{qb:?}");
    assert!(slide.contact_time_s > 4.99);
}

proptest! {
    /// Any push, degenerate or not, gives an error or a finite outcome: never NaN.
    #[test]
    fn any_push_is_an_error_or_finite(
        l in prop_oneof![Just(0.0), Just(f64::NAN), -0.1f64..0.3],
        w in 0.0f64..0.3,
        theta in -10.0f64..10.0,
        edge in 0usize..4,
        offset in prop_oneof![Just(f64::INFINITY), -0.2f64..0.2],
        speed in prop_oneof![Just(0.0), -0.01f64..0.05],
        dur in prop_oneof![Just(0.0), Just(f64::NAN), 0.0f64..20.0],
        straight in proptest::bool::ANY,
        vx in -0.05f64..0.05, vy in -0.05f64..0.05, mu_p in 0.0f64..2.0,
    ) {
        let push = Push {
            start: PlanarPose::new(0.1, -0.2, theta),
            size: BoxSize::new(l, w),
            edge: Edge::ALL[edge],
            offset_m: offset,
            motion: if straight {
                PusherMotion::WorldStraight { velocity_m_s: [vx, vy], mu_pusher: mu_p }
            } else {
                PusherMotion::BodyNormal { speed_m_s: speed }
            },
            duration_s: dur,
            pusher_radius_m: 0.01,
        };
        let viscous = slp_planner::Viscous::new(2.0, 2.0 * 0.03f64.powi(2)).unwrap();
        if let Ok(out) = simulate(&viscous, &push) {
            prop_assert!(out.pose.is_finite() && out.mean_force_n.is_finite());
        }
        if let Ok(patch) = CoulombPatch::uniform(l, w, 0.5, 1.0)
            && let Ok(out) = simulate(&patch, &push)
        {
            prop_assert!(out.pose.is_finite() && out.mean_force_n.is_finite());
        }
    }
}

/// Midpoint rule on an `n x n` grid of the uniform patch: independent of the closed form.
fn brute(a: f64, b: f64, tw: &Twist, n: usize) -> [f64; 3] {
    let mut out = [0.0; 3];
    let wgt = 1.0 / (n * n) as f64;
    for i in 0..n {
        for j in 0..n {
            let x = a * (2.0 * (i as f64 + 0.5) / n as f64 - 1.0);
            let y = b * (2.0 * (j as f64 + 0.5) / n as f64 - 1.0);
            let v = tw.point_velocity([x, y]);
            let s = (v[0] * v[0] + v[1] * v[1]).sqrt();
            if s > 0.0 {
                let (fx, fy) = (-wgt * v[0] / s, -wgt * v[1] / s);
                out[0] += fx;
                out[1] += fy;
                out[2] += x * fy - y * fx;
            }
        }
    }
    out
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]
    /// The closed form (and its far-field quadrature) against a 400 x 400 midpoint rule, for
    /// random boxes and twists (centre of rotation anywhere, inside the patch included).
    #[test]
    fn closed_form_matches_brute_force_on_random_twists(
        l in 0.02f64..0.2, w in 0.02f64..0.2,
        xc in -0.2f64..0.2, yc in -0.2f64..0.2, om in prop_oneof![-2.0f64..-0.01, 0.01f64..2.0],
    ) {
        let patch = CoulombPatch::uniform(l, w, 1.0, 1.0).unwrap();
        // The twist rotating about (xc, yc).
        let tw = Twist::new(yc * om, -xc * om, om);
        let f = patch.friction(&tw).unwrap();
        let g = brute(0.5 * l, 0.5 * w, &tw, 400);
        // Midpoint error: O(1/n) where the centre of rotation is inside, O(1/n^2) elsewhere.
        prop_assert!((f.fx_n - g[0]).abs() < 2e-3, "{f:?} {g:?}");
        prop_assert!((f.fy_n - g[1]).abs() < 2e-3, "{f:?} {g:?}");
        prop_assert!((f.m_nm - g[2]).abs() < 2e-3 * l.hypot(w), "{f:?} {g:?}");
    }
}
