//! Criterion benches of the hinged-pair model: one contact solve (frictionless, sticking), one
//! push prediction of each pusher motion, one learner update, one free-bend-range search.
#![allow(clippy::unwrap_used)]

use criterion::{Criterion, criterion_group, criterion_main};
use slp_hal::PlanarPose;
use slp_planner::hinged::{PairEkf, PairObservation, PairPush};
use slp_planner::{BoxSize, Contact, ContactMode, Edge, HingedPair, Noise, PusherMotion, Viscous};
use std::hint::black_box;

fn pair() -> HingedPair {
    let v = |a1: f64, c: f64| Viscous::new(a1, a1 * c * c).unwrap();
    HingedPair::new(
        [BoxSize::new(0.08, 0.05); 2],
        [[0.038, 0.0], [-0.047, 0.0]],
        [v(2.0, 0.025), v(3.0, 0.03)],
    )
    .unwrap()
}

fn bench_hinged(c: &mut Criterion) {
    let pair = pair();
    let frictionless = Contact {
        point_m: [0.01, -0.025],
        normal: [0.0, 1.0],
        pusher_velocity_m_s: [0.0, 0.01],
        mu_pusher: 0.0,
    };
    let stick = Contact {
        mu_pusher: 1.0,
        ..frictionless
    };
    assert_eq!(
        pair.solve_contact(0, 0.1, &stick).unwrap().mode,
        ContactMode::Sticking
    );
    c.bench_function("hinged_solve_frictionless", |b| {
        b.iter(|| {
            pair.solve_contact(0, black_box(0.1), &frictionless)
                .unwrap()
        })
    });
    c.bench_function("hinged_solve_sticking", |b| {
        b.iter(|| pair.solve_contact(0, black_box(0.1), &stick).unwrap())
    });
    let base = PlanarPose::new(0.35, 0.1, 0.0);
    let push = PairPush {
        start: [base, pair.other_pose(0, &base, 0.0)],
        pushed: 0,
        edge: Edge::NegY,
        offset_m: 0.01,
        motion: PusherMotion::BodyNormal { speed_m_s: 0.01 },
        duration_s: 4.0,
        pusher_radius_m: 0.015,
    };
    let straight = PairPush {
        motion: PusherMotion::WorldStraight {
            velocity_m_s: [0.0, 0.01],
            mu_pusher: 0.2,
        },
        ..push
    };
    c.bench_function("hinged_push_body_normal_4cm", |b| {
        b.iter(|| pair.simulate(black_box(&push)).unwrap())
    });
    // The planner's three durations of one primitive (the RRT's 4 s, 1 s, 0.25 s here): one
    // integration cut at each, against three separate ones.
    let durations = [0.25, 1.0, 4.0];
    c.bench_function("hinged_push_three_durations_one_integration", |b| {
        b.iter(|| {
            let mut last = None;
            pair.simulate_times(black_box(&push), &durations, &mut |_, o| last = Some(o))
                .unwrap();
            last
        })
    });
    c.bench_function("hinged_push_three_durations_separately", |b| {
        b.iter(|| {
            durations.map(|duration_s| {
                pair.simulate(black_box(&PairPush { duration_s, ..push }))
                    .unwrap()
            })
        })
    });
    c.bench_function("hinged_push_world_straight_200", |b| {
        b.iter(|| pair.simulate(black_box(&straight)).unwrap())
    });
    let out = pair.simulate(&push).unwrap();
    let obs = PairObservation {
        poses: out.poses,
        mean_force_n: Some(out.mean_force_n),
    };
    let guess = pair
        .with_params([Viscous::new(1.0, 1e-3).unwrap(); 2])
        .unwrap();
    let ekf = PairEkf::new(guess, 1.5, Noise::default()).unwrap();
    c.bench_function("hinged_ekf_update", |b| {
        b.iter(|| {
            let mut e = ekf;
            e.update(black_box(&push), &obs).unwrap();
            e
        })
    });
    c.bench_function("hinged_bend_range", |b| {
        b.iter(|| pair.bend_range(black_box(0.0), 0.001).unwrap())
    });
}

criterion_group!(benches, bench_hinged);
criterion_main!(benches);
