//! The hinged-pair viscous model against independent truths: a derivative-free minimisation of
//! the dissipation (written here, in the world frame, with its own parametrisation of the
//! feasible motions), the limits (a frictionless second box is a single box; an immovable
//! second box pins the first at the anchor; a straight pair pushed along its axis translates),
//! the power balance of the force, relabelling symmetry, the free bend range against a closed
//! form, the learner on synthetic outcomes, and bad inputs.
#![allow(clippy::unwrap_used, clippy::needless_range_loop)]

use slp_hal::PlanarPose;
use slp_planner::hinged::{BendRange, PairEkf, PairObservation, PairPush};
use slp_planner::{
    BoxSize, Contact, ContactMode, Edge, HingedPair, Noise, Push, PusherMotion, Viscous, simulate,
};

fn v(a1: f64, c: f64) -> Viscous {
    Viscous::new(a1, a1 * c * c).unwrap()
}

fn rot(th: f64, p: [f64; 2]) -> [f64; 2] {
    let (s, c) = th.sin_cos();
    [c * p[0] - s * p[1], s * p[0] + c * p[1]]
}

/// `J r = (-r_y, r_x)`.
fn j(r: [f64; 2]) -> [f64; 2] {
    [-r[1], r[0]]
}

fn dot(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

/// Derivative-free pattern search (compass search) of a smooth function of `N` variables,
/// halving the step on failure down to `tol`.
fn compass<const N: usize>(
    f: impl Fn(&[f64; N]) -> f64,
    x0: [f64; N],
    step0: f64,
    tol: f64,
) -> [f64; N] {
    let mut x = x0;
    let mut fx = f(&x);
    let mut step = step0;
    while step > tol {
        let mut improved = false;
        for i in 0..N {
            for s in [1.0, -1.0] {
                let mut y = x;
                y[i] += s * step;
                let fy = f(&y);
                if fy < fx {
                    x = y;
                    fx = fy;
                    improved = true;
                }
            }
        }
        if !improved {
            step *= 0.5;
        }
    }
    x
}

/// The world-frame twists `(v_p, w_p, v_o, w_o)` of the minimum-dissipation motion of the pair
/// at `poses` with box `p` pushed frictionlessly at body point `c` along body normal `n` with
/// speed `vn`: parametrised by `(s, w_p, w_o)`, `v_p = (vn - w_p n.Jc) n + s t` (the contact
/// constraint), `v_o` from the anchor (the pin).
fn brute_force_normal(
    pair: &HingedPair,
    poses: [PlanarPose; 2],
    p: usize,
    c: [f64; 2],
    n: [f64; 2],
    vn: f64,
) -> ([f64; 2], f64, [f64; 2], f64) {
    let o = 1 - p;
    let th = poses[p].theta_rad;
    let nw = rot(th, n);
    let tw = [nw[1], -nw[0]];
    let cw = rot(th, c);
    let anchor = pair.anchor_world(p, &poses[p]);
    let rp = [anchor[0] - poses[p].x_m, anchor[1] - poses[p].y_m];
    let ro = [anchor[0] - poses[o].x_m, anchor[1] - poses[o].y_m];
    let (mp, mo) = (pair.params[p], pair.params[o]);
    let motion = |x: &[f64; 3]| {
        let (s, wp, wo) = (x[0], x[1], x[2]);
        let k = vn - wp * dot(nw, j(cw));
        let vp = [k * nw[0] + s * tw[0], k * nw[1] + s * tw[1]];
        let va = [vp[0] + wp * j(rp)[0], vp[1] + wp * j(rp)[1]];
        let vo = [va[0] - wo * j(ro)[0], va[1] - wo * j(ro)[1]];
        (vp, wp, vo, wo)
    };
    let d = |x: &[f64; 3]| {
        let (vp, wp, vo, wo) = motion(x);
        mp.alpha1 * dot(vp, vp)
            + mp.alpha2 * wp * wp
            + mo.alpha1 * dot(vo, vo)
            + mo.alpha2 * wo * wo
    };
    let x = compass(d, [0.0; 3], 0.05, 1e-13);
    motion(&x)
}

/// The same with the contact point's whole velocity imposed (a sticking contact): free
/// `(w_p, w_o)`.
fn brute_force_stick(
    pair: &HingedPair,
    poses: [PlanarPose; 2],
    p: usize,
    c: [f64; 2],
    vc_body: [f64; 2],
) -> ([f64; 2], f64, [f64; 2], f64) {
    let o = 1 - p;
    let th = poses[p].theta_rad;
    let cw = rot(th, c);
    let vcw = rot(th, vc_body);
    let anchor = pair.anchor_world(p, &poses[p]);
    let rp = [anchor[0] - poses[p].x_m, anchor[1] - poses[p].y_m];
    let ro = [anchor[0] - poses[o].x_m, anchor[1] - poses[o].y_m];
    let (mp, mo) = (pair.params[p], pair.params[o]);
    let motion = |x: &[f64; 2]| {
        let (wp, wo) = (x[0], x[1]);
        let vp = [vcw[0] - wp * j(cw)[0], vcw[1] - wp * j(cw)[1]];
        let va = [vp[0] + wp * j(rp)[0], vp[1] + wp * j(rp)[1]];
        let vo = [va[0] - wo * j(ro)[0], va[1] - wo * j(ro)[1]];
        (vp, wp, vo, wo)
    };
    let d = |x: &[f64; 2]| {
        let (vp, wp, vo, wo) = motion(x);
        mp.alpha1 * dot(vp, vp)
            + mp.alpha2 * wp * wp
            + mo.alpha1 * dot(vo, vo)
            + mo.alpha2 * wo * wo
    };
    let x = compass(d, [0.0; 2], 0.5, 1e-13);
    motion(&x)
}

/// World-frame centre velocities and rates of a solution's body twists.
fn world_twists(sol: &slp_planner::PairSolution, poses: [PlanarPose; 2]) -> [([f64; 2], f64); 2] {
    [0, 1].map(|i| {
        let t = sol.twists[i];
        (rot(poses[i].theta_rad, [t.vx_m_s, t.vy_m_s]), t.w_rad_s)
    })
}

/// The hinged-pair scenario's geometry (two 8 x 5 cm boxes, anchor 2 mm inside box 0's +x face,
/// 7 mm outside box 1's -x face).
fn builtin_like(params: [Viscous; 2]) -> HingedPair {
    HingedPair::new(
        [BoxSize::new(0.08, 0.05); 2],
        [[0.038, 0.0], [-0.047, 0.0]],
        params,
    )
    .unwrap()
}

/// Geometries covering the degenerate cases: straight, anchor at a corner, anchor far out on a
/// link, unequal boxes.
fn geometries() -> Vec<(&'static str, HingedPair)> {
    vec![
        ("builtin", builtin_like([v(2.0, 0.025), v(2.0, 0.025)])),
        (
            "corner anchor",
            HingedPair::new(
                [BoxSize::new(0.10, 0.06), BoxSize::new(0.06, 0.04)],
                [[0.05, 0.03], [-0.03, -0.02]],
                [v(3.0, 0.03), v(1.0, 0.02)],
            )
            .unwrap(),
        ),
        (
            "far anchor",
            HingedPair::new(
                [BoxSize::new(0.08, 0.05), BoxSize::new(0.08, 0.08)],
                [[0.30, 0.01], [-0.10, 0.0]],
                [v(1.5, 0.02), v(4.0, 0.035)],
            )
            .unwrap(),
        ),
    ]
}

#[test]
fn frictionless_push_matches_a_brute_force_minimisation_of_the_dissipation() {
    let mut worst = 0.0f64;
    let mut cases = 0;
    for (name, pair) in geometries() {
        for bend in [0.0, 1e-9, 0.15, -0.4, 1.2] {
            for pushed in [0, 1] {
                for edge in Edge::ALL {
                    for u_frac in [0.0, 0.6, -0.9] {
                        let size = pair.sizes[pushed];
                        let (_, half) = edge.half_extents(size);
                        let u = u_frac * half;
                        let base = PlanarPose::new(0.4, -0.05, 0.7);
                        let mut poses = [base; 2];
                        poses[1 - pushed] = pair.other_pose(pushed, &base, bend);
                        let n = edge.inward_normal();
                        let c = edge.contact_point(size, u);
                        let vn = 0.01;
                        let contact = Contact {
                            point_m: c,
                            normal: n,
                            pusher_velocity_m_s: [vn * n[0], vn * n[1]],
                            mu_pusher: 0.0,
                        };
                        let sol = pair.solve_contact(pushed, bend, &contact).unwrap();
                        assert_eq!(sol.mode, ContactMode::Sliding);
                        let w = world_twists(&sol, poses);
                        let (vp, wp, vo, wo) = brute_force_normal(&pair, poses, pushed, c, n, vn);
                        let o = 1 - pushed;
                        let err = [
                            (w[pushed].0[0] - vp[0]).abs(),
                            (w[pushed].0[1] - vp[1]).abs(),
                            (w[pushed].1 - wp).abs() * 0.05,
                            (w[o].0[0] - vo[0]).abs(),
                            (w[o].0[1] - vo[1]).abs(),
                            (w[o].1 - wo).abs() * 0.05,
                        ]
                        .into_iter()
                        .fold(0.0, f64::max);
                        assert!(
                            err < 1e-8,
                            "{name} bend {bend} box {pushed} {edge:?} u {u}: error {err:e} m/s"
                        );
                        // The force is normal and its power is the dissipation.
                        let f = sol.force_n;
                        assert!((f[0] * n[1] - f[1] * n[0]).abs() < 1e-12);
                        let (mp, mo) = (pair.params[pushed], pair.params[o]);
                        let diss = mp.alpha1 * dot(vp, vp)
                            + mp.alpha2 * wp * wp
                            + mo.alpha1 * dot(vo, vo)
                            + mo.alpha2 * wo * wo;
                        let power = dot(f, n) * vn;
                        assert!(
                            (power - diss).abs() < 1e-9 * diss.max(1e-12),
                            "{name}: power {power} vs dissipation {diss}"
                        );
                        worst = worst.max(err);
                        cases += 1;
                    }
                }
            }
        }
    }
    println!("{cases} contact solves, worst twist error against the brute force {worst:.2e} m/s");
}

#[test]
fn sticking_contact_matches_the_brute_force_and_lies_in_the_cone() {
    let mut stick = 0;
    let mut slide = 0;
    for (name, pair) in geometries() {
        for bend in [0.0, 0.3, -0.8] {
            for pushed in [0, 1] {
                for (edge, u, vt) in [
                    (Edge::NegY, 0.0, 0.0),
                    (Edge::NegX, 0.01, 0.001),
                    (Edge::PosY, -0.02, -0.002),
                    (Edge::PosX, 0.015, 0.02),
                ] {
                    let size = pair.sizes[pushed];
                    let n = edge.inward_normal();
                    let t = edge.tangent();
                    let c = edge.contact_point(size, u);
                    let vn = 0.01;
                    let vb = [vn * n[0] + vt * t[0], vn * n[1] + vt * t[1]];
                    let mu = 0.3;
                    let contact = Contact {
                        point_m: c,
                        normal: n,
                        pusher_velocity_m_s: vb,
                        mu_pusher: mu,
                    };
                    let sol = pair.solve_contact(pushed, bend, &contact).unwrap();
                    let fn_ = dot(sol.force_n, n);
                    let ft = dot(sol.force_n, t);
                    assert!(fn_ > 0.0);
                    assert!(
                        ft.abs() <= mu * fn_ * (1.0 + 1e-9),
                        "{name}: outside the cone"
                    );
                    let base = PlanarPose::new(0.3, 0.1, -0.2);
                    let mut poses = [base; 2];
                    poses[1 - pushed] = pair.other_pose(pushed, &base, bend);
                    let w = world_twists(&sol, poses);
                    // The contact point's normal velocity is the pusher's, always.
                    let tw = sol.twists[pushed];
                    let vc = tw.point_velocity(c);
                    assert!((dot(vc, n) - vn).abs() < 1e-12);
                    match sol.mode {
                        ContactMode::Sticking => {
                            stick += 1;
                            assert!((vc[0] - vb[0]).abs() < 1e-12 && (vc[1] - vb[1]).abs() < 1e-12);
                            let (vp, wp, vo, wo) = brute_force_stick(&pair, poses, pushed, c, vb);
                            let o = 1 - pushed;
                            for (a, b) in [
                                (w[pushed].0[0], vp[0]),
                                (w[pushed].0[1], vp[1]),
                                (w[pushed].1 * 0.05, wp * 0.05),
                                (w[o].0[0], vo[0]),
                                (w[o].0[1], vo[1]),
                                (w[o].1 * 0.05, wo * 0.05),
                            ] {
                                assert!((a - b).abs() < 1e-8, "{name} {edge:?}: {a} vs {b}");
                            }
                        }
                        ContactMode::Sliding => {
                            slide += 1;
                            // On the cone's edge, and sliding against the friction.
                            assert!((ft.abs() - mu * fn_).abs() < 1e-9 * fn_);
                            let slip = dot(vb, t) - dot(vc, t);
                            assert!(slip * ft > 0.0, "{name}: friction must oppose the slip");
                        }
                        ContactMode::Separating => panic!("pushing contact separated"),
                    }
                }
            }
        }
    }
    println!("{stick} sticking and {slide} sliding contacts");
    assert!(stick > 10 && slide > 3, "both modes must be exercised");
}

#[test]
fn a_frictionless_second_box_leaves_a_single_box() {
    for pushed in [0, 1] {
        let mut params = [v(2.0, 0.03); 2];
        params[1 - pushed] = v(2e-7, 0.01);
        let pair = builtin_like(params);
        let single = params[pushed];
        let start0 = PlanarPose::new(0.35, 0.1, 0.2);
        let start = {
            let mut s = [start0; 2];
            s[1 - pushed] = pair.other_pose(pushed, &start0, 0.1);
            s
        };
        for (edge, u) in [(Edge::NegY, 0.01), (Edge::PosX, -0.015), (Edge::PosY, 0.03)] {
            for motion in [
                PusherMotion::BodyNormal { speed_m_s: 0.01 },
                PusherMotion::WorldStraight {
                    velocity_m_s: {
                        let n = rot(start0.theta_rad, edge.inward_normal());
                        [0.01 * n[0] + 0.002 * n[1], 0.01 * n[1] - 0.002 * n[0]]
                    },
                    mu_pusher: 0.2,
                },
            ] {
                let push = PairPush {
                    start,
                    pushed,
                    edge,
                    offset_m: u,
                    motion,
                    duration_s: 4.0,
                    pusher_radius_m: 0.015,
                };
                let out = pair.simulate(&push).unwrap();
                let truth = simulate(&single, &push.single(&pair)).unwrap();
                let q = out.poses[pushed];
                let e = (q.x_m - truth.pose.x_m)
                    .hypot(q.y_m - truth.pose.y_m)
                    .max(0.05 * (q.theta_rad - truth.pose.theta_rad).abs());
                assert!(
                    e < 1e-6,
                    "box {pushed} {edge:?} {motion:?}: {e:e} ({q:?} vs {:?})",
                    truth.pose
                );
                assert!((out.mean_force_n - truth.mean_force_n).abs() < 1e-5 * truth.mean_force_n);
                // The dragged box still hangs on the anchor.
                assert!(pair.anchor_gap_m(&out.poses) < 1e-12);
            }
        }
    }
}

#[test]
fn an_immovable_second_box_pins_the_first_at_the_anchor() {
    let pair = builtin_like([v(2.0, 0.025), v(2e7, 0.025)]);
    let start0 = PlanarPose::new(0.35, 0.1, 0.0);
    let start = [start0, pair.other_pose(0, &start0, 0.0)];
    let (edge, u, vn, t) = (Edge::NegY, -0.02, 0.01, 3.0);
    let push = PairPush {
        start,
        pushed: 0,
        edge,
        offset_m: u,
        motion: PusherMotion::BodyNormal { speed_m_s: vn },
        duration_s: t,
        pusher_radius_m: 0.015,
    };
    let out = pair.simulate(&push).unwrap();
    // Rotation about the fixed anchor r: the contact point c moves at w J (c - r), whose normal
    // component is vn.
    let r = pair.anchor_in_boxes[0];
    let c = edge.contact_point(pair.sizes[0], u);
    let n = edge.inward_normal();
    let w = vn / dot(n, j([c[0] - r[0], c[1] - r[1]]));
    let th = w * t;
    let anchor = pair.anchor_world(0, &start0);
    let centre = rot(th, [-r[0], -r[1]]);
    let truth = PlanarPose::new(anchor[0] + centre[0], anchor[1] + centre[1], th);
    let q = out.poses[0];
    println!("pinned: model {q:?}, closed form {truth:?}");
    assert!((q.x_m - truth.x_m).abs() < 1e-6 && (q.y_m - truth.y_m).abs() < 1e-6);
    assert!((q.theta_rad - truth.theta_rad).abs() < 1e-5);
    let b = out.poses[1];
    assert!((b.x_m - start[1].x_m).hypot(b.y_m - start[1].y_m) < 1e-6);
}

#[test]
fn a_straight_pair_pushed_along_its_axis_translates_with_the_summed_resistance() {
    // Anchor on the common axis, push through both centres and the anchor (the push line
    // through the anchor): pure translation, force vn (alpha1_0 + alpha1_1).
    let pair = builtin_like([v(2.0, 0.025), v(5.0, 0.04)]);
    let start0 = PlanarPose::new(0.3, 0.0, 0.4);
    let start = [start0, pair.other_pose(0, &start0, 0.0)];
    for motion in [
        PusherMotion::BodyNormal { speed_m_s: 0.01 },
        PusherMotion::WorldStraight {
            velocity_m_s: rot(0.4, [0.01, 0.0]),
            mu_pusher: 0.3,
        },
    ] {
        let push = PairPush {
            start,
            pushed: 0,
            edge: Edge::NegX,
            offset_m: 0.0,
            motion,
            duration_s: 5.0,
            pusher_radius_m: 0.015,
        };
        let out = pair.simulate(&push).unwrap();
        let d = rot(0.4, [0.05, 0.0]);
        for i in 0..2 {
            let q = out.poses[i];
            assert!(
                (q.x_m - start[i].x_m - d[0]).abs() < 1e-9,
                "{motion:?} box {i}: {q:?}"
            );
            assert!((q.y_m - start[i].y_m - d[1]).abs() < 1e-9);
            assert!((q.theta_rad - 0.4).abs() < 1e-9);
        }
        assert!(
            (out.mean_force_n - 0.01 * 7.0).abs() < 1e-9,
            "{}",
            out.mean_force_n
        );
        assert!(!out.overlapped);
    }
}

#[test]
fn relabelling_the_boxes_gives_the_same_push() {
    for (name, pair) in geometries() {
        let swapped = HingedPair::new(
            [pair.sizes[1], pair.sizes[0]],
            [pair.anchor_in_boxes[1], pair.anchor_in_boxes[0]],
            [pair.params[1], pair.params[0]],
        )
        .unwrap();
        let base = PlanarPose::new(0.4, 0.0, -0.3);
        let start = [base, pair.other_pose(0, &base, 0.35)];
        for motion in [
            PusherMotion::BodyNormal { speed_m_s: 0.012 },
            PusherMotion::WorldStraight {
                velocity_m_s: rot(-0.3, [0.002, 0.01]),
                mu_pusher: 0.2,
            },
        ] {
            let push = PairPush {
                start,
                pushed: 0,
                edge: Edge::NegY,
                offset_m: 0.012,
                motion,
                duration_s: 4.0,
                pusher_radius_m: 0.015,
            };
            let a = pair.simulate(&push).unwrap();
            let b = swapped
                .simulate(&PairPush {
                    start: [start[1], start[0]],
                    pushed: 1,
                    ..push
                })
                .unwrap();
            for i in 0..2 {
                let (p, q) = (a.poses[i], b.poses[1 - i]);
                assert!(
                    (p.x_m - q.x_m).abs() < 1e-12
                        && (p.y_m - q.y_m).abs() < 1e-12
                        && (p.theta_rad - q.theta_rad).abs() < 1e-12,
                    "{name} {motion:?}: {p:?} vs {q:?}"
                );
            }
            assert!((a.bend_rad + b.bend_rad).abs() < 1e-12);
        }
    }
}

#[test]
fn the_push_integration_converges_and_keeps_the_anchor() {
    // RK4 in steps of BODY_NORMAL_STEP_M of travel against the same RK4 with steps 4x shorter,
    // done by chaining 64 pushes of a 64th of the travel (one step each; the state carries over
    // exactly): the planner's longest push (8 cm), every geometry, pushed box, edge, three
    // offsets and three start bends.
    let step = slp_planner::hinged::BODY_NORMAL_STEP_M;
    let (speed, duration) = (0.02, 4.0);
    assert!((speed * duration / 64.0 - step / 4.0).abs() < 1e-12);
    let base = PlanarPose::new(0.4, 0.1, 0.5);
    let (mut errors, mut cases, mut bent) = (Vec::new(), 0, 0);
    for (name, pair) in geometries() {
        for pushed in 0..2 {
            for edge in Edge::ALL {
                let (_, half) = edge.half_extents(pair.sizes[pushed]);
                for u in [0.0, 0.6 * half, -0.9 * half] {
                    for bend in [0.0, 0.6, -1.2] {
                        let mut start = [base; 2];
                        start[1 - pushed] = pair.other_pose(pushed, &base, bend);
                        let push = PairPush {
                            start,
                            pushed,
                            edge,
                            offset_m: u,
                            motion: PusherMotion::BodyNormal { speed_m_s: speed },
                            duration_s: duration,
                            pusher_radius_m: 0.015,
                        };
                        let coarse = pair.simulate(&push).unwrap();
                        let mut s = start;
                        for _ in 0..64 {
                            s = pair
                                .simulate(&PairPush {
                                    start: s,
                                    duration_s: duration / 64.0,
                                    ..push
                                })
                                .unwrap()
                                .poses;
                        }
                        let mut e = 0.0f64;
                        for i in 0..2 {
                            let (a, b) = (coarse.poses[i], s[i]);
                            e = e
                                .max((a.x_m - b.x_m).abs())
                                .max((a.y_m - b.y_m).abs())
                                .max((a.theta_rad - b.theta_rad).abs());
                        }
                        errors.push(e);
                        assert!(
                            pair.anchor_gap_m(&coarse.poses) < 1e-12,
                            "{name} {pushed} {edge:?}"
                        );
                        cases += 1;
                        bent += usize::from((coarse.bend_rad - bend).abs() > 0.05);
                    }
                }
            }
        }
    }
    errors.sort_by(f64::total_cmp);
    let (median, worst) = (errors[errors.len() / 2], errors[errors.len() - 1]);
    println!(
        "RK4 in {step} m steps against 4x shorter, {cases} pushes: median {median:.2e}, \
         worst {worst:.2e} (m or rad)"
    );
    // Typically a few tenths of a micrometre; a tenth of a millimetre where a push folds the pair by two
    // radians: nothing next to a camera's millimetres.
    assert!(median < 1e-6, "{median:e}");
    assert!(worst < 1e-4, "{worst:e}");
    // Most pushes bend the pair (the rest push through the anchor or along the pair).
    assert!(bent * 2 > cases, "{bent} of {cases} bent");
}

#[test]
fn one_integration_cut_at_several_times_is_simulate_of_each_shorter_push() {
    // The planner's shared integration: cut at the push's own duration only, it is simulate
    // bit for bit; cut at several times, each outcome is simulate of that shorter push within
    // the integration's error. Unhinged-limit and limited pairs, both members pushed, both motions.
    let base = PlanarPose::new(0.4, 0.1, 0.5);
    let limited = builtin_like([v(2.0, 0.025); 2]);
    let range = limited.bend_range(0.0, 0.0).unwrap();
    assert!(matches!(range, BendRange::Limited { .. }));
    let limited = limited.with_bend_limits(range);
    let times = [0.125, 0.5, 1.25, 2.0];
    let mut checked = 0;
    let mut worst = [0.0f64; 2];
    for (name, pair, bend) in [("free", geometries()[1].1, 0.6), ("limited", limited, 0.0)] {
        for pushed in 0..2 {
            for motion in [
                PusherMotion::BodyNormal { speed_m_s: 0.02 },
                PusherMotion::WorldStraight {
                    velocity_m_s: rot(base.theta_rad, [0.0, 0.02]),
                    mu_pusher: 0.3,
                },
            ] {
                let start = [base, pair.other_pose(0, &base, bend)];
                let push = PairPush {
                    start,
                    pushed,
                    edge: Edge::NegY,
                    offset_m: 0.01,
                    motion,
                    duration_s: 2.0,
                    pusher_radius_m: 0.015,
                };
                let mut got = Vec::new();
                pair.simulate_times(&push, &times, &mut |k, o| got.push((k, o)))
                    .unwrap();
                assert_eq!(got.iter().map(|g| g.0).collect::<Vec<_>>(), [0, 1, 2, 3]);
                // The overlap flag is sampled at the integration's steps (so a short push alone,
                // in finer steps, can see a touch the shared steps miss), and once set it stays.
                for w in got.windows(2) {
                    assert!(!w[0].1.overlapped || w[1].1.overlapped, "{name} {pushed}");
                }
                // Cut only at the push's own duration: simulate, bit for bit.
                let mut whole = None;
                pair.simulate_times(&push, &[2.0], &mut |_, o| whole = Some(o))
                    .unwrap();
                assert_eq!(
                    whole,
                    Some(pair.simulate(&push).unwrap()),
                    "{name} {pushed}"
                );
                for (k, o) in &got {
                    let alone = pair
                        .simulate(&PairPush {
                            duration_s: times[*k],
                            ..push
                        })
                        .unwrap();
                    for i in 0..2 {
                        let (a, b) = (o.poses[i], alone.poses[i]);
                        let e = (a.x_m - b.x_m)
                            .abs()
                            .max((a.y_m - b.y_m).abs())
                            .max((a.theta_rad - b.theta_rad).abs());
                        let w = &mut worst[usize::from(name == "limited")];
                        *w = w.max(e);
                    }
                    assert!((o.contact_time_s - alone.contact_time_s).abs() < 1e-9);
                    checked += 1;
                }
            }
        }
    }
    assert_eq!(checked, 2 * 2 * 2 * times.len());
    println!(
        "shared against separate integrations: free {:.1e}, limited {:.1e} (m or rad)",
        worst[0], worst[1]
    );
    // Free: RK4's error (the shared integration's steps between the times are not those of
    // the shorter pushes alone), a few micrometres.
    assert!(worst[0] < 1e-5, "{:e}", worst[0]);
    // At a bend limit the motion has a kink (the lock sets in): the integration steps to it
    // inside the step (without that, fixed steps crossed it at first order, 1.6 mm apart here).
    assert!(worst[1] < 1e-5, "{:e}", worst[1]);
    // Times that are not ascending in (0, duration] are refused, and nothing is reported.
    let pair = geometries()[1].1;
    let push = PairPush {
        start: [base, pair.other_pose(0, &base, 0.6)],
        pushed: 0,
        edge: Edge::NegY,
        offset_m: 0.01,
        motion: PusherMotion::BodyNormal { speed_m_s: 0.02 },
        duration_s: 2.0,
        pusher_radius_m: 0.015,
    };
    for bad in [
        &[0.5, 0.25][..],
        &[0.0, 1.0],
        &[-1.0],
        &[1.0, 1.0],
        &[2.5],
        &[f64::NAN],
    ] {
        let mut n = 0;
        let e = pair
            .simulate_times(&push, bad, &mut |_, _| n += 1)
            .unwrap_err();
        assert!(e.to_string().contains("push time"), "{bad:?}: {e}");
        assert_eq!(n, 0, "{bad:?}");
    }
}

#[test]
fn the_free_bend_range_of_the_builtin_pair_is_the_closed_form() {
    let pair = builtin_like([v(2.0, 0.025); 2]);
    // Box 0's corner (0.002, -0.025) from the anchor meets box 1's face 7 mm beyond it:
    // 0.002 cos b + 0.025 sin |b| = 0.007.
    let r = 0.025f64.hypot(0.002);
    let b = (0.007 / r).asin() - 0.002f64.atan2(0.025);
    let BendRange::Limited { lo_rad, hi_rad } = pair.bend_range(0.0, 0.0).unwrap() else {
        panic!("the builtin pair is limited");
    };
    println!("bend range [{lo_rad:.6}, {hi_rad:.6}], closed form +-{b:.6}");
    assert!((hi_rad - b).abs() < 1e-7 && (lo_rad + b).abs() < 1e-7);
    let range = pair.bend_range(0.0, 0.0).unwrap();
    assert!(range.contains(0.9 * b) && !range.contains(1.1 * b) && !range.contains(-1.1 * b));
    // A long link never touches; a colliding bend is an error.
    assert_eq!(
        geometries()[2].1.bend_range(0.0, 0.0).unwrap(),
        BendRange::Free
    );
    assert!(pair.bend_range(0.5, 0.0).is_err());
    assert!(pair.bend_range(f64::NAN, 0.0).is_err());
}

#[test]
fn bad_inputs_are_errors_not_nan() {
    let pair = builtin_like([v(2.0, 0.025); 2]);
    let base = PlanarPose::new(0.35, 0.1, 0.0);
    let good = PairPush {
        start: [base, pair.other_pose(0, &base, 0.0)],
        pushed: 0,
        edge: Edge::NegY,
        offset_m: 0.01,
        motion: PusherMotion::BodyNormal { speed_m_s: 0.01 },
        duration_s: 3.0,
        pusher_radius_m: 0.015,
    };
    assert!(pair.simulate(&good).is_ok());
    let bad = [
        PairPush { pushed: 2, ..good },
        PairPush {
            start: [PlanarPose::new(f64::NAN, 0.1, 0.0), good.start[1]],
            ..good
        },
        PairPush {
            start: [good.start[0], PlanarPose::new(0.4, f64::INFINITY, 0.0)],
            ..good
        },
        PairPush {
            offset_m: 0.05,
            ..good
        },
        PairPush {
            offset_m: f64::NAN,
            ..good
        },
        PairPush {
            duration_s: 0.0,
            ..good
        },
        PairPush {
            motion: PusherMotion::BodyNormal { speed_m_s: 0.0 },
            ..good
        },
        PairPush {
            motion: PusherMotion::WorldStraight {
                velocity_m_s: [0.0, -0.01],
                mu_pusher: 0.2,
            },
            ..good
        },
        // Start poses 1 cm off the hinge.
        PairPush {
            start: [base, PlanarPose::new(0.445, 0.1, 0.0)],
            ..good
        },
    ];
    for (k, p) in bad.iter().enumerate() {
        assert!(pair.simulate(p).is_err(), "case {k} accepted");
    }
    assert!(
        HingedPair::new(
            [BoxSize::new(0.0, 0.05); 2],
            pair.anchor_in_boxes,
            pair.params
        )
        .is_err()
    );
    assert!(HingedPair::new(pair.sizes, [[f64::NAN, 0.0], [0.0, 0.0]], pair.params).is_err());
    let zero = Viscous {
        alpha1: 0.0,
        alpha2: 1.0,
    };
    assert!(HingedPair::new(pair.sizes, pair.anchor_in_boxes, [zero, pair.params[1]]).is_err());
    let c = Contact {
        point_m: [0.0, -0.025],
        normal: [0.0, 1.0],
        pusher_velocity_m_s: [0.0, 0.01],
        mu_pusher: 0.2,
    };
    assert!(pair.solve_contact(0, f64::NAN, &c).is_err());
    assert!(
        pair.solve_contact(
            0,
            0.0,
            &Contact {
                normal: [0.0, 2.0],
                ..c
            }
        )
        .is_err()
    );
    assert!(
        pair.solve_contact(
            0,
            0.0,
            &Contact {
                mu_pusher: -1.0,
                ..c
            }
        )
        .is_err()
    );
    // Pulling away is a separating contact: nothing moves.
    let away = pair
        .solve_contact(
            0,
            0.0,
            &Contact {
                pusher_velocity_m_s: [0.0, -0.01],
                ..c
            },
        )
        .unwrap();
    assert_eq!(away.mode, ContactMode::Separating);
    // A single-box push is the pushed box's.
    let single: Push = good.single(&pair);
    assert_eq!(single.start, base);
}

/// Pushes that move a pair around (both boxes pushed, several faces).
fn training_pushes(pair: &HingedPair, start: [PlanarPose; 2]) -> Vec<PairPush> {
    let mut out = vec![];
    let mut s = start;
    for (k, (pushed, edge, u)) in [
        (0, Edge::NegY, 0.02),
        (1, Edge::PosY, -0.02),
        (0, Edge::NegX, 0.01),
        (1, Edge::NegY, 0.03),
        (0, Edge::PosY, -0.03),
        (1, Edge::PosX, 0.0),
        (0, Edge::NegY, -0.01),
        (1, Edge::NegY, -0.025),
    ]
    .into_iter()
    .enumerate()
    {
        let push = PairPush {
            start: s,
            pushed,
            edge,
            offset_m: u,
            motion: PusherMotion::BodyNormal {
                speed_m_s: 0.01 + 0.001 * k as f64,
            },
            duration_s: 3.0,
            pusher_radius_m: 0.015,
        };
        s = pair.simulate(&push).unwrap().poses;
        out.push(push);
    }
    out
}

#[test]
fn the_pair_learner_recovers_the_parameters_from_both_boxes_outcomes() {
    let truth = builtin_like([v(3.0, 0.028), v(1.2, 0.02)]);
    let start0 = PlanarPose::new(0.35, 0.1, 0.0);
    let start = [start0, truth.other_pose(0, &start0, 0.0)];
    let pushes = training_pushes(&truth, start);
    for with_force in [true, false] {
        let guess = truth.with_params([v(1.0, 0.04), v(1.0, 0.04)]).unwrap();
        let mut ekf = PairEkf::new(guess, 1.5, Noise::default()).unwrap();
        let mut first_err = 0.0;
        let mut last_err = 0.0;
        for (k, push) in pushes.iter().enumerate() {
            let out = truth.simulate(push).unwrap();
            let pred = ekf.predict(push).unwrap();
            let err = (0..2)
                .map(|i| {
                    (pred.poses[i].x_m - out.poses[i].x_m)
                        .hypot(pred.poses[i].y_m - out.poses[i].y_m)
                })
                .fold(0.0, f64::max);
            if k == 0 {
                first_err = err;
            }
            last_err = err;
            let obs = PairObservation {
                poses: out.poses,
                mean_force_n: with_force.then_some(out.mean_force_n),
            };
            ekf.update(push, &obs).unwrap();
        }
        let est = ekf.estimate();
        println!(
            "force {with_force}: c {:?} (truth 0.028, 0.020) +- {:?}, alpha1 ratio {:.3} (truth 0.4), alpha1_0 {:.3} (truth 3.0); prediction error first {:.2} mm, last {:.3} mm",
            est.c_m,
            est.c_std_m,
            est.alpha1_ratio,
            est.params[0].alpha1,
            first_err * 1e3,
            last_err * 1e3
        );
        assert!((est.c_m[0] / 0.028 - 1.0).abs() < 0.02, "{est:?}");
        assert!((est.c_m[1] / 0.020 - 1.0).abs() < 0.02, "{est:?}");
        assert!((est.alpha1_ratio / 0.4 - 1.0).abs() < 0.03, "{est:?}");
        assert!(last_err < 5e-4 && last_err < 0.1 * first_err);
        assert_eq!(est.force_seen, with_force);
        if with_force {
            assert!((est.params[0].alpha1 / 3.0 - 1.0).abs() < 0.03, "{est:?}");
        }
    }
}

#[test]
fn a_c_prior_learns_the_load_ratio_from_the_first_pushes_and_keeps_the_cs() {
    // The executor's case: each box's c known to a footprint's guess, the friction loads (one
    // mass guess for both) wrong by a ratio of 2.5.
    let truth = builtin_like([v(1.0, 0.025), v(2.5, 0.022)]);
    let guess = truth.with_params([v(1.0, 0.025), v(1.0, 0.022)]).unwrap();
    let ekf0 = PairEkf::with_c_prior(guess, 1.0, 0.25, Noise::default()).unwrap();
    // The prior is the one asked for.
    let e0 = ekf0.estimate();
    for (i, c) in [0.025, 0.022].into_iter().enumerate() {
        assert!((e0.c_m[i] - c).abs() < 1e-12);
        assert!((e0.c_std_m[i] / (0.25 * c) - 1.0).abs() < 1e-9, "{e0:?}");
    }
    assert!((e0.ln_ratio_std - 2f64.sqrt()).abs() < 1e-9, "{e0:?}");
    let start0 = PlanarPose::new(0.35, 0.1, 0.0);
    let start = [start0, truth.other_pose(0, &start0, 0.0)];
    let pushes = training_pushes(&truth, start);
    let mut ekf = ekf0;
    let mut equal = PairEkf::new(guess, 1.0, Noise::default()).unwrap();
    for push in &pushes[..2] {
        let obs = PairObservation {
            poses: truth.simulate(push).unwrap().poses,
            mean_force_n: None,
        };
        ekf.update(push, &obs).unwrap();
        equal.update(push, &obs).unwrap();
    }
    let (est, eq) = (ekf.estimate(), equal.estimate());
    let c_drift = |e: &slp_planner::hinged::PairEstimate| {
        (e.c_m[0] / 0.025 - 1.0)
            .abs()
            .max((e.c_m[1] / 0.022 - 1.0).abs())
    };
    println!(
        "after 2 pushes: c prior: ratio {:.3} (truth 2.5), c drift {:.3}; equal priors: ratio {:.3}, c drift {:.3}",
        est.alpha1_ratio,
        c_drift(&est),
        eq.alpha1_ratio,
        c_drift(&eq)
    );
    assert!((est.alpha1_ratio / 2.5 - 1.0).abs() < 0.1, "{est:?}");
    assert!(c_drift(&est) < 0.1, "{est:?}");
    // And the third push is predicted better than the guess predicts it.
    let out = truth.simulate(&pushes[2]).unwrap();
    let err = |f: &PairEkf| {
        let p = f.predict(&pushes[2]).unwrap();
        (0..2)
            .map(|i| (p.poses[i].x_m - out.poses[i].x_m).hypot(p.poses[i].y_m - out.poses[i].y_m))
            .fold(0.0, f64::max)
    };
    println!(
        "third push: guess {:.2} mm, learned {:.3} mm",
        err(&ekf0) * 1e3,
        err(&ekf) * 1e3
    );
    assert!(err(&ekf) < 0.2 * err(&ekf0));
    for (s1, sc) in [
        (0.0, 0.25),
        (1.0, -0.1),
        (f64::NAN, 0.25),
        (1.0, f64::INFINITY),
    ] {
        let e = PairEkf::with_c_prior(guess, s1, sc, Noise::default()).unwrap_err();
        assert!(e.to_string().contains("std"), "{e}");
    }
}

#[test]
fn the_pair_learner_refuses_bad_observations_and_stays_unchanged() {
    let pair = builtin_like([v(2.0, 0.025); 2]);
    let base = PlanarPose::new(0.35, 0.1, 0.0);
    let push = PairPush {
        start: [base, pair.other_pose(0, &base, 0.0)],
        pushed: 0,
        edge: Edge::NegY,
        offset_m: 0.01,
        motion: PusherMotion::BodyNormal { speed_m_s: 0.01 },
        duration_s: 3.0,
        pusher_radius_m: 0.015,
    };
    let mut ekf = PairEkf::new(pair, 1.0, Noise::default()).unwrap();
    let before = ekf;
    let out = pair.simulate(&push).unwrap();
    for obs in [
        PairObservation {
            poses: [PlanarPose::new(f64::NAN, 0.0, 0.0), out.poses[1]],
            mean_force_n: None,
        },
        PairObservation {
            poses: out.poses,
            mean_force_n: Some(f64::NAN),
        },
        PairObservation {
            poses: out.poses,
            mean_force_n: Some(-1.0),
        },
    ] {
        assert!(ekf.update(&push, &obs).is_err());
        assert_eq!(ekf, before);
    }
    assert!(PairEkf::new(pair, 0.0, Noise::default()).is_err());
    assert!(PairEkf::new(pair, f64::NAN, Noise::default()).is_err());
}

/// The world-frame twists of the minimum-dissipation RIGID motion of the pair (both boxes turn
/// together) under a frictionless push: free `(s, w)`.
fn brute_force_rigid(
    pair: &HingedPair,
    poses: [PlanarPose; 2],
    p: usize,
    c: [f64; 2],
    n: [f64; 2],
    vn: f64,
) -> ([f64; 2], f64, [f64; 2], f64) {
    let o = 1 - p;
    let th = poses[p].theta_rad;
    let nw = rot(th, n);
    let tw = [nw[1], -nw[0]];
    let cw = rot(th, c);
    let d_o = [poses[o].x_m - poses[p].x_m, poses[o].y_m - poses[p].y_m];
    let (mp, mo) = (pair.params[p], pair.params[o]);
    let motion = |x: &[f64; 2]| {
        let (s, w) = (x[0], x[1]);
        let k = vn - w * dot(nw, j(cw));
        let vp = [k * nw[0] + s * tw[0], k * nw[1] + s * tw[1]];
        let vo = [vp[0] + w * j(d_o)[0], vp[1] + w * j(d_o)[1]];
        (vp, w, vo, w)
    };
    let d = |x: &[f64; 2]| {
        let (vp, wp, vo, wo) = motion(x);
        mp.alpha1 * dot(vp, vp)
            + mp.alpha2 * wp * wp
            + mo.alpha1 * dot(vo, vo)
            + mo.alpha2 * wo * wo
    };
    let x = compass(d, [0.0; 2], 0.05, 1e-13);
    motion(&x)
}

#[test]
fn at_a_bend_limit_the_pair_moves_as_one_rigid_body_while_pushed_into_it() {
    let free = builtin_like([v(2.0, 0.025), v(3.0, 0.03)]);
    let range = free.bend_range(0.0, 0.0).unwrap();
    let BendRange::Limited { lo_rad, hi_rad } = range else {
        panic!("limited");
    };
    let pair = free.with_bend_limits(range);
    let mut locked = 0;
    let mut released = 0;
    for bend in [lo_rad, hi_rad] {
        for pushed in [0, 1] {
            for (edge, u) in [
                (Edge::NegY, 0.0),
                (Edge::PosY, 0.02),
                (Edge::NegY, -0.03),
                (Edge::PosY, -0.02),
            ] {
                let size = pair.sizes[pushed];
                let n = edge.inward_normal();
                let c = edge.contact_point(size, u);
                let vn = 0.01;
                let contact = Contact {
                    point_m: c,
                    normal: n,
                    pusher_velocity_m_s: [vn * n[0], vn * n[1]],
                    mu_pusher: 0.0,
                };
                let base = PlanarPose::new(0.4, 0.0, 0.3);
                let mut poses = [base; 2];
                poses[1 - pushed] = pair.other_pose(pushed, &base, bend);
                let unlimited = free.solve_contact(pushed, bend, &contact).unwrap();
                let rate = unlimited.twists[1].w_rad_s - unlimited.twists[0].w_rad_s;
                let into = (bend == hi_rad && rate > 0.0) || (bend == lo_rad && rate < 0.0);
                let sol = pair.solve_contact(pushed, bend, &contact).unwrap();
                assert_eq!(sol.locked, into);
                if !into {
                    released += 1;
                    assert_eq!(sol, unlimited, "moving away from the limit is free");
                    continue;
                }
                locked += 1;
                let (vp, wp, vo, wo) = brute_force_rigid(&pair, poses, pushed, c, n, vn);
                let w = world_twists(&sol, poses);
                let o = 1 - pushed;
                for (a, b) in [
                    (w[pushed].0[0], vp[0]),
                    (w[pushed].0[1], vp[1]),
                    (w[pushed].1 * 0.05, wp * 0.05),
                    (w[o].0[0], vo[0]),
                    (w[o].0[1], vo[1]),
                    (w[o].1 * 0.05, wo * 0.05),
                ] {
                    assert!(
                        (a - b).abs() < 1e-8,
                        "bend {bend} box {pushed} {edge:?}: {a} vs {b}"
                    );
                }
                // The limit pushes back against the bend the free motion wanted.
                let m_on_1 = if pushed == 1 {
                    sol.limit_moment_nm
                } else {
                    -sol.limit_moment_nm
                };
                assert!(
                    m_on_1 * rate < 0.0,
                    "the lock must resist: {m_on_1} vs rate {rate}"
                );
            }
        }
    }
    println!("{locked} locked and {released} released contacts at the limits");
    assert!(locked >= 4 && released >= 4);

    // A push that bends the pair: with the limits it stops at the limit, no overlap; without,
    // the footprints overlap.
    let base = PlanarPose::new(0.35, 0.1, 0.0);
    let push = PairPush {
        start: [base, pair.other_pose(0, &base, 0.0)],
        pushed: 1,
        edge: Edge::NegY,
        offset_m: 0.03,
        motion: PusherMotion::WorldStraight {
            velocity_m_s: [0.0, 0.01],
            mu_pusher: 0.2,
        },
        duration_s: 6.0,
        pusher_radius_m: 0.015,
    };
    let through = free.simulate(&push).unwrap();
    let stopped = pair.simulate(&push).unwrap();
    println!(
        "bend without limits {:.3} (overlap {}), with {:.3} (limits {lo_rad:.3}, {hi_rad:.3})",
        through.bend_rad, through.overlapped, stopped.bend_rad
    );
    assert!(through.overlapped && !stopped.overlapped);
    assert!(stopped.bend_rad <= hi_rad + 1e-12 && stopped.bend_rad >= lo_rad - 1e-12);
    assert!((stopped.bend_rad - hi_rad).abs() < 1e-9 || (stopped.bend_rad - lo_rad).abs() < 1e-9);
    assert!(pair.anchor_gap_m(&stopped.poses) < 1e-12);
    // A start beyond the limits is refused.
    let bent = PairPush {
        start: [base, pair.other_pose(0, &base, hi_rad + 0.1)],
        ..push
    };
    assert!(pair.simulate(&bent).is_err());
    assert!(free.simulate(&bent).is_ok());
}

#[test]
fn the_coulomb_equivalent_is_a_fixed_point_of_the_boxes_speeds() {
    let pair = builtin_like([v(1.0, 0.025); 2]);
    let base = PlanarPose::new(0.35, 0.1, 0.0);
    let push = PairPush {
        start: [base, pair.other_pose(0, &base, 0.0)],
        pushed: 0,
        edge: Edge::NegX,
        offset_m: 0.015,
        motion: PusherMotion::BodyNormal { speed_m_s: 0.02 },
        duration_s: 1.0,
        pusher_radius_m: 0.015,
    };
    let mu_w = [1.2, 0.9];
    let c = [0.025, 0.03];
    let eq = pair.coulomb_equivalent(&push, mu_w, c, 30).unwrap();
    let out = eq.simulate(&push).unwrap();
    for i in 0..2 {
        let (a, b) = (push.start[i], out.poses[i]);
        let s = (b.x_m - a.x_m)
            .hypot(b.y_m - a.y_m)
            .hypot(c[i] * (b.theta_rad - a.theta_rad))
            / push.duration_s;
        let a1 = eq.params[i].alpha1;
        println!("box {i}: alpha1 {a1:.3}, mu W / s = {:.3}", mu_w[i] / s);
        assert!((a1 * s / mu_w[i] - 1.0).abs() < 1e-3, "box {i}");
        assert!((eq.params[i].c_m() - c[i]).abs() < 1e-12);
    }
    // (A box dragged so slowly that it would stop is the other fixed point, where the speed
    // clamp of 1e-3 of the pusher's binds: the iteration's answer is then a pinned box.)
    assert!(pair.coulomb_equivalent(&push, [0.0, 1.0], c, 3).is_err());
    assert!(
        pair.coulomb_equivalent(&push, mu_w, [f64::NAN, 0.03], 3)
            .is_err()
    );
    // A speed-scaled learner on outcomes of the Coulomb-equivalent truth learns its c's.
    let truth_at_1 = pair.with_params([0, 1].map(|i| v(mu_w[i], c[i]))).unwrap();
    let truth = PairEkf::new(truth_at_1, 1.0, Noise::default())
        .unwrap()
        .with_speed_scaling(true);
    let guess = pair.with_params([v(1.0, 0.04), v(3.0, 0.02)]).unwrap();
    let mut ekf = PairEkf::new(guess, 1.0, Noise::default())
        .unwrap()
        .with_speed_scaling(true);
    for p in training_pushes(&pair, push.start).iter().take(5) {
        let out = truth.predict(p).unwrap();
        ekf.update(
            p,
            &PairObservation {
                poses: out.poses,
                mean_force_n: None,
            },
        )
        .unwrap();
    }
    let est = ekf.estimate();
    println!("speed-scaled learner: {est:?}");
    assert!((est.c_m[0] / c[0] - 1.0).abs() < 0.05 && (est.c_m[1] / c[1] - 1.0).abs() < 0.05);
    assert!((est.alpha1_ratio / 0.75 - 1.0).abs() < 0.05);
}
