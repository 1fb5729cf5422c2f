//! `LearnedFriction` against the planner's Coulomb references (a different physics from its
//! limit surface): what it recovers, when it selects the offset model, and its input checks.

use slp_hal::PlanarPose;
use slp_planner::{
    BoxSize, CoulombPatch, Edge, EstimatorKind, ExecModel, LearnedFriction, LoadShifted,
    MotionModel, Noise, Observation, OffsetCentre, Push, PusherMotion, PusherTrack, QuasiStatic,
    simulate_pusher_path,
};

/// Faces, offsets (fractions of the half face), directions off the normal (degrees) and
/// travel (m) of a fixed push sequence: all four faces, both turning senses, straight and
/// oblique.
const PUSHES: [(Edge, f64, f64, f64); 10] = [
    (Edge::NegY, 0.3, 0.0, 0.05),
    (Edge::PosX, -0.25, 15.0, 0.05),
    (Edge::PosY, 0.1, -20.0, 0.06),
    (Edge::NegX, 0.4, 0.0, 0.04),
    (Edge::NegY, -0.35, 25.0, 0.05),
    (Edge::PosX, 0.2, -25.0, 0.05),
    (Edge::PosY, -0.4, 10.0, 0.04),
    (Edge::NegX, -0.1, -15.0, 0.06),
    (Edge::NegY, 0.0, 20.0, 0.05),
    (Edge::PosX, 0.45, 0.0, 0.04),
];

/// Deterministic camera-like noise (0.3 mm, 0.15 degree scale) from a counter.
fn jitter(k: usize) -> [f64; 3] {
    let h = |s: f64| ((k as f64 * s).sin() * 43_758.545).fract() - 0.5;
    [
        6e-4 * h(12.9898),
        6e-4 * h(78.233),
        0.3f64.to_radians() * h(37.719),
    ]
}

/// Runs the push sequence on `truth` (pusher friction `mu_p`), teaching `model` along each
/// track; the box is put back at the same place between pushes. Returns the worst prediction
/// error (mm, degrees) from the third push on.
fn teach<L: QuasiStatic>(
    model: &mut LearnedFriction,
    truth: &L,
    size: BoxSize,
    mu_p: f64,
    pushes: usize,
) -> (f64, f64) {
    let radius = 0.012;
    let mut worst = (0.0f64, 0.0f64);
    let mut theta = 0.3;
    for (k, &(edge, frac, angle_deg, travel)) in PUSHES.iter().cycle().take(pushes).enumerate() {
        let start = PlanarPose::new(0.4, 0.0, theta);
        let (h, half) = edge.half_extents(size);
        let (n, t) = (edge.inward_normal(), edge.tangent());
        let a = angle_deg.to_radians();
        let dir = [
            a.cos() * n[0] + a.sin() * t[0],
            a.cos() * n[1] + a.sin() * t[1],
        ];
        let u = frac * half;
        let gap = 0.004;
        let q0 = [
            -h * n[0] + u * t[0] - (radius + gap) * n[0],
            -h * n[1] + u * t[1] - (radius + gap) * n[1],
        ];
        let (speed, dt) = (0.02, 0.02);
        let steps = ((travel + gap) / (speed * dt)).ceil() as usize;
        let path: Vec<[f64; 2]> = (0..=steps)
            .map(|i| {
                let s = speed * dt * i as f64;
                start.transform_point([q0[0] + s * dir[0], q0[1] + s * dir[1]])
            })
            .collect();
        let end = simulate_pusher_path(truth, start, size, edge, &path, dt, radius, mu_p)
            .expect("truth rollout")
            .pose;
        let j = jitter(k);
        let seen = PlanarPose::new(end.x_m + j[0], end.y_m + j[1], end.theta_rad + j[2]);
        let dw = start.transform_point(dir);
        let dw = [dw[0] - start.x_m, dw[1] - start.y_m];
        let push = Push {
            start,
            size,
            edge,
            offset_m: u,
            motion: PusherMotion::WorldStraight {
                velocity_m_s: [speed * dw[0], speed * dw[1]],
                mu_pusher: 0.2,
            },
            duration_s: travel / speed,
            pusher_radius_m: radius,
        };
        let track = PusherTrack {
            points_m: path,
            dt_s: dt,
            // What a caller assumes; the learner must not use it.
            mu_pusher: 0.9,
            radius_m: radius,
        };
        let predicted = model
            .predict_along(&push, &track)
            .expect("prediction")
            .outcome
            .pose;
        if k >= 2 {
            let mm = 1e3 * (predicted.x_m - seen.x_m).hypot(predicted.y_m - seen.y_m);
            let deg = (predicted.theta_rad - seen.theta_rad).abs().to_degrees();
            worst = (worst.0.max(mm), worst.1.max(deg));
        }
        model
            .update_along(
                &push,
                &track,
                &Observation {
                    pose: seen,
                    mean_force_n: None,
                },
            )
            .expect("update");
        theta = end.theta_rad;
    }
    worst
}

fn noise() -> Noise {
    Noise {
        position_m: 4e-4,
        angle_rad: 0.25f64.to_radians(),
        ..Noise::default()
    }
}

/// A uniform Coulomb patch at zero push height (no load shift) and pusher friction 0.3: the
/// learned pusher friction is within 25 % of it (measured 0.292), and the viscous `c` the fit
/// is equivalent to is within 16 % of the patch's on every face at 0.1 and 0.25 of the half face
/// and within 30 % at 0.45 (measured: 0.3-15 %, and 27 % on the long faces at 0.45, where the
/// patch's `c` grows with the offset faster than one limit-surface exponent for both face
/// directions allows), 12 % on average; the shift stays under 3 mm.
#[test]
fn recovers_the_pusher_friction_and_c_of_a_coulomb_patch() {
    let size = BoxSize::new(0.09, 0.07);
    let patch = CoulombPatch::uniform(size.length_m, size.width_m, 0.5, 4.0).unwrap();
    let mut m = LearnedFriction::for_box(size, 0.4, noise()).unwrap();
    let worst = teach(&mut m, &patch, size, 0.3, 10);
    let p = m.parameters().unwrap();

    assert!(
        (p.mu_pusher.0 / 0.3 - 1.0).abs() < 0.25,
        "mu_p {:?} ({worst:?})",
        p.mu_pusher
    );
    assert!(
        p.mu_pusher.1 > 0.0 && p.mu_pusher.1 < 0.15,
        "{:?}",
        p.mu_pusher
    );
    let mut rel = Vec::new();
    for edge in Edge::ALL {
        let (_, half) = edge.half_extents(size);
        for frac in [0.1, 0.25, 0.45] {
            let want = patch.equivalent_c_at(size, edge, frac * half).unwrap();
            let got = m.equivalent_c_at(size, edge, frac * half).unwrap();
            rel.push((edge, frac, got / want - 1.0));
        }
    }
    let worst_c = rel.iter().map(|r| r.2.abs()).fold(0.0, f64::max);
    let worst_inner = rel
        .iter()
        .filter(|r| r.1 < 0.3)
        .map(|r| r.2.abs())
        .fold(0.0, f64::max);
    let mean_c = rel.iter().map(|r| r.2.abs()).sum::<f64>() / rel.len() as f64;
    assert!(
        worst_c < 0.3 && worst_inner < 0.16 && mean_c < 0.12,
        "{rel:?} ({p:?})"
    );
    assert!(p.shift_m.0.abs() < 0.003, "shift {:?}", p.shift_m);
    assert!(!m.offset_selected(), "{p:?}");
    assert!(worst.0 < 3.0 && worst.1 < 2.5, "{worst:?}");
    println!("mu_p {:?}, c {rel:?}, worst {worst:?}", p.mu_pusher);
}

/// A load-shifted grid pushed with friction 0.15 and 0.45: the learned pusher friction orders
/// them and each is within 35 % (the load shift and the grid are not the learner's model).
#[test]
fn tells_a_slippery_pusher_from_a_sticky_one_on_a_load_shifted_box() {
    let size = BoxSize::new(0.08, 0.1);
    let mut got = Vec::new();
    for mu_p in [0.15, 0.45] {
        let truth = LoadShifted::grid(size.length_m, size.width_m, 4, 0.5, 4.0, 0.02).unwrap();
        let mut m = LearnedFriction::for_box(size, 0.4, noise()).unwrap();
        teach(&mut m, &truth, size, mu_p, 10);
        let p = m.parameters().unwrap();
        assert!(
            (p.mu_pusher.0 / mu_p - 1.0).abs() < 0.35,
            "{mu_p}: {:?}",
            p.mu_pusher
        );
        // mu z_p = 10 mm of load shift at the maximum friction force.
        assert!(p.shift_m.0 > 0.002, "{mu_p}: shift {:?}", p.shift_m);
        got.push(p.mu_pusher.0);
    }
    assert!(got[0] < got[1], "{got:?}");
}

/// A box whose mass sits 9 mm off its footprint's centre selects the offset model, with the
/// offset within 3 mm; the same box with its mass centred does not.
#[test]
fn selects_the_offset_model_when_the_load_is_off_centre_and_not_when_centred() {
    let size = BoxSize::new(0.1, 0.08);
    for (d, expect) in [([0.009, -0.004], true), ([0.0, 0.0], false)] {
        let mut pts = Vec::new();
        for i in 0..4 {
            for j in 0..4 {
                pts.push([
                    size.length_m * ((f64::from(i) + 0.5) / 4.0 - 0.5) - d[0],
                    size.width_m * ((f64::from(j) + 0.5) / 4.0 - 0.5) - d[1],
                ]);
            }
        }
        let truth = OffsetCentre {
            inner: LoadShifted::from_points(&pts, 0.4, 4.0, 0.02).unwrap(),
            d_m: d,
        };
        let mut m = LearnedFriction::for_box(size, 0.4, noise()).unwrap();
        let worst = teach(&mut m, &truth, size, 0.25, 10);
        let p = m.parameters().unwrap();
        assert_eq!(m.offset_selected(), expect, "{d:?}: {p:?}");
        if expect {
            let (o, sd) = p.offset_m.unwrap();
            assert!(
                (o[0] - d[0]).abs() < 0.003 && (o[1] - d[1]).abs() < 0.003,
                "{o:?} +- {sd:?} against {d:?}"
            );
            assert!(sd[0] > 0.0 && sd[0] < 0.003, "{sd:?}");
            assert!(p.offset_log_bayes > 1.1, "{p:?}");
        } else {
            assert!(p.offset_m.is_none() && p.offset_log_bayes < 1.1, "{p:?}");
        }
        assert!(worst.0 < 4.0 && worst.1 < 4.0, "{d:?}: {worst:?}");
    }
}

fn a_push() -> (Push, PusherTrack) {
    let size = BoxSize::new(0.08, 0.06);
    let start = PlanarPose::new(0.4, 0.0, 0.0);
    let push = Push {
        start,
        size,
        edge: Edge::NegY,
        offset_m: 0.01,
        motion: PusherMotion::BodyNormal { speed_m_s: 0.02 },
        duration_s: 2.0,
        pusher_radius_m: 0.01,
    };
    let track = PusherTrack {
        points_m: (0..=40)
            .map(|k| [0.41, -0.045 + 0.001 * f64::from(k)])
            .collect(),
        dt_s: 0.05,
        mu_pusher: 0.2,
        radius_m: 0.01,
    };
    (push, track)
}

#[test]
fn bad_inputs_are_errors_and_leave_the_model_unchanged() {
    let (push, track) = a_push();
    let mut m = LearnedFriction::for_box(push.size, 0.4, noise()).unwrap();
    let ok = Observation {
        pose: PlanarPose::new(0.4, 0.02, 0.1),
        mean_force_n: None,
    };
    m.update_along(&push, &track, &ok).unwrap();
    let before = m.clone();
    let nan_pose = Observation {
        pose: PlanarPose::new(f64::NAN, 0.0, 0.0),
        ..ok
    };
    assert!(m.update_along(&push, &track, &nan_pose).is_err());
    let empty = PusherTrack {
        points_m: Vec::new(),
        ..track.clone()
    };
    assert!(m.update_along(&push, &empty, &ok).is_err());
    assert!(m.predict_along(&push, &empty).is_err());
    let mut nan_track = track.clone();
    nan_track.points_m[3][1] = f64::NAN;
    assert!(m.update_along(&push, &nan_track, &ok).is_err());
    let zero_dt = PusherTrack {
        dt_s: 0.0,
        ..track.clone()
    };
    assert!(m.update_along(&push, &zero_dt, &ok).is_err());
    let bad_push = Push {
        start: PlanarPose::new(0.4, f64::INFINITY, 0.0),
        ..push
    };
    assert!(m.update_along(&bad_push, &track, &ok).is_err());
    assert!(m.predict(&bad_push).is_err());
    let beyond = Push {
        offset_m: 0.05,
        ..push
    };
    assert!(m.update(&beyond, &ok).is_err());
    assert_eq!(m, before);
    assert!(LearnedFriction::for_box(BoxSize::new(0.0, 0.1), 0.4, noise()).is_err());
    assert!(LearnedFriction::for_box(push.size, f64::NAN, noise()).is_err());
    assert!(<LearnedFriction as ExecModel>::for_box(EstimatorKind::Rls, push.size, 0.4).is_err());
}

/// Through the executor's interface: the estimator's name, a model for it, a primitive learned
/// without a track, the viscous model it hands the planner.
#[test]
fn the_friction_estimator_runs_through_the_exec_model_interface() {
    assert!(EstimatorKind::ALL.contains(&EstimatorKind::Friction));
    assert_eq!(EstimatorKind::Friction.name(), "friction");
    let (push, _) = a_push();
    let mut m =
        <LearnedFriction as ExecModel>::for_box(EstimatorKind::Friction, push.size, 0.4).unwrap();
    let world = slp_planner::CoulombModel {
        mu: 0.4,
        mass_kg: 0.4,
        layout: slp_planner::Layout::Grid(4),
    };
    let observed = Observation {
        pose: world.predict(&push).unwrap().outcome.pose,
        mean_force_n: None,
    };
    let report = slp_planner::learn_step(&mut m, &push, &observed).unwrap();
    assert!(report.prediction_error_m.is_finite());
    assert_eq!(ExecModel::estimate(&m).pushes, 1);
    let v = ExecModel::viscous(&m);
    let c = m.viscous_c().unwrap();
    assert!((v.c_m() - c).abs() < 1e-9 * c, "{v:?} {c}");
}
