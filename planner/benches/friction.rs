//! Criterion benches of `LearnedFriction`: one contact solve of its law, one prediction along a
//! pusher track, and one update (the whole refit) after 1, 4 and 8 pushes of a box on a
//! load-shifted grid (pushes on all faces, off centre and off normal).
#![allow(clippy::unwrap_used)]

use criterion::{Criterion, criterion_group, criterion_main};
use slp_hal::PlanarPose;
use slp_planner::{
    BoxSize, Contact, Edge, FrictionLaw, LearnedFriction, LoadShifted, Noise, Observation, Push,
    PusherMotion, PusherTrack, QuasiStatic, simulate_pusher_path,
};
use std::hint::black_box;

/// The k-th push of a fixed sequence on a box at rest at the same place: push, track, end.
fn push_k(truth: &LoadShifted, size: BoxSize, k: usize) -> (Push, PusherTrack, Observation) {
    let edges = [Edge::NegY, Edge::PosX, Edge::PosY, Edge::NegX];
    let edge = edges[k % 4];
    let frac = [0.3, -0.25, 0.1, 0.4, -0.35, 0.2, -0.4, -0.1][k % 8];
    let angle = f64::to_radians([0.0, 15.0, -20.0, 0.0, 25.0, -25.0, 10.0, -15.0][k % 8]);
    let start = PlanarPose::new(0.4, 0.0, 0.1 * k as f64);
    let (h, half) = edge.half_extents(size);
    let (n, t) = (edge.inward_normal(), edge.tangent());
    let dir = [
        f64::cos(angle) * n[0] + f64::sin(angle) * t[0],
        f64::cos(angle) * n[1] + f64::sin(angle) * t[1],
    ];
    let (r, u, gap, dt, speed) = (0.012, frac * half, 0.004, 0.02, 0.02);
    let q0 = [
        -h * n[0] + u * t[0] - (r + gap) * n[0],
        -h * n[1] + u * t[1] - (r + gap) * n[1],
    ];
    let points: Vec<[f64; 2]> = (0..=130)
        .map(|i| {
            let s = speed * dt * f64::from(i);
            start.transform_point([q0[0] + s * dir[0], q0[1] + s * dir[1]])
        })
        .collect();
    let end = simulate_pusher_path(truth, start, size, edge, &points, dt, r, 0.3)
        .unwrap()
        .pose;
    let push = Push {
        start,
        size,
        edge,
        offset_m: u,
        motion: PusherMotion::BodyNormal { speed_m_s: speed },
        duration_s: 2.5,
        pusher_radius_m: r,
    };
    let track = PusherTrack {
        points_m: points,
        dt_s: dt,
        mu_pusher: 0.2,
        radius_m: r,
    };
    (
        push,
        track,
        Observation {
            pose: end,
            mean_force_n: None,
        },
    )
}

fn bench_friction(c: &mut Criterion) {
    let law = FrictionLaw::new(0.03, 1.7, 0.1, -0.2, 0.008, [0.003, -0.002]).unwrap();
    let contact = Contact {
        point_m: [0.015, -0.03],
        normal: [0.0, 1.0],
        pusher_velocity_m_s: [0.004, 0.02],
        mu_pusher: 0.3,
    };
    c.bench_function("friction_law_contact_solve", |b| {
        b.iter(|| law.solve_contact(black_box(&contact)).unwrap())
    });
    let size = BoxSize::new(0.09, 0.07);
    let truth = LoadShifted::grid(size.length_m, size.width_m, 4, 0.5, 4.0, 0.02).unwrap();
    let noise = Noise {
        position_m: 7e-4,
        angle_rad: 0.4f64.to_radians(),
        ..Noise::default()
    };
    let mut group = c.benchmark_group("friction_learner");
    group.sample_size(10);
    for learned in [1usize, 4, 8] {
        let mut m = LearnedFriction::for_box(size, 0.4, noise).unwrap();
        for k in 0..learned - 1 {
            let (p, t, o) = push_k(&truth, size, k);
            m.update_along(&p, &t, &o).unwrap();
        }
        let (p, t, o) = push_k(&truth, size, learned - 1);
        group.bench_function(format!("update_to_{learned}_pushes"), |b| {
            b.iter(|| {
                let mut n = m.clone();
                n.update_along(black_box(&p), &t, &o).unwrap();
                n
            })
        });
        group.bench_function(format!("predict_along_after_{}_pushes", learned - 1), |b| {
            b.iter(|| m.predict_along(black_box(&p), &t).unwrap())
        });
    }
    group.finish();
}

criterion_group!(benches, bench_friction);
criterion_main!(benches);
