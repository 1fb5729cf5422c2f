//! Criterion benches of the motion models: the Coulomb load for one twist (closed form, far
//! field, the simulator's 4 x 4 support points), the quasi-static push solve (sticking and
//! sliding), one viscous prediction (centred and with a shifted centre of friction), one learner
//! update (the paper's law, the RLS, the 3-state RLS on the primitive and along a pusher track,
//! the load-shifted Coulomb model's friction learner along the track).
#![allow(clippy::unwrap_used)]

use criterion::{Criterion, criterion_group, criterion_main};
use slp_hal::PlanarPose;
use slp_planner::{
    BoxSize, CProfile, Contact, ContactMode, CoulombPatch, Edge, Layout, LearnedLoadShift,
    LoadShifted, LogEkf, Noise, Observation, PaperLaw, Push, PusherMotion, PusherTrack,
    QuasiStatic, ShiftEkf, ShiftedViscous, Twist, Viscous, simulate,
};
use std::hint::black_box;

fn bench_coulomb(c: &mut Criterion) {
    let patch = CoulombPatch::uniform(0.1, 0.06, 0.5, 2.0).unwrap();
    let grid = CoulombPatch::grid(0.1, 0.06, 4, 0.5, 2.0).unwrap();
    // Centre of rotation inside the patch: the closed form.
    let inside = Twist::new(0.01, 0.02, 0.5);
    // Centre of rotation 20 half-diagonals away: Gauss-Legendre.
    let far = Twist::new(0.5, 0.3, 0.5);
    c.bench_function("coulomb_friction_closed_form", |b| {
        b.iter(|| patch.friction(black_box(&inside)).unwrap())
    });
    c.bench_function("coulomb_friction_far_field", |b| {
        b.iter(|| patch.friction(black_box(&far)).unwrap())
    });
    c.bench_function("coulomb_friction_grid4x4", |b| {
        b.iter(|| grid.friction(black_box(&inside)).unwrap())
    });
    let stick = Contact {
        point_m: [0.01, -0.03],
        normal: [0.0, 1.0],
        pusher_velocity_m_s: [0.0, 0.01],
        mu_pusher: 0.2,
    };
    let slide = Contact {
        point_m: [0.04, -0.03],
        pusher_velocity_m_s: [0.006, 0.01],
        ..stick
    };
    let stick = Contact {
        mu_pusher: 1.0,
        ..stick
    };
    assert_eq!(
        patch.solve_contact(&stick).unwrap().mode,
        ContactMode::Sticking
    );
    assert_eq!(
        patch.solve_contact(&slide).unwrap().mode,
        ContactMode::Sliding
    );
    c.bench_function("coulomb_push_solve_sticking", |b| {
        b.iter(|| patch.solve_contact(black_box(&stick)).unwrap())
    });
    c.bench_function("coulomb_push_solve_sliding", |b| {
        b.iter(|| patch.solve_contact(black_box(&slide)).unwrap())
    });
}

fn push() -> Push {
    Push {
        start: PlanarPose::new(0.3, 0.1, 0.4),
        size: BoxSize::new(0.08, 0.06),
        edge: Edge::NegY,
        offset_m: 0.012,
        motion: PusherMotion::BodyNormal { speed_m_s: 0.01 },
        duration_s: 5.0,
        pusher_radius_m: 0.01,
    }
}

fn bench_viscous_and_learner(c: &mut Criterion) {
    let m = Viscous::new(3.0, 3.0 * 0.025_f64.powi(2)).unwrap();
    let p = push();
    c.bench_function("viscous_prediction_eq6_8", |b| {
        b.iter(|| {
            m.position_controlled(black_box(p.start), p.edge, p.offset_m, 0.01, 5.0)
                .unwrap()
        })
    });
    c.bench_function("viscous_simulate_body_normal", |b| {
        b.iter(|| simulate(&m, black_box(&p)).unwrap())
    });
    let out = simulate(&m, &p).unwrap();
    let obs = Observation {
        pose: out.pose,
        mean_force_n: None,
    };
    let guess = Viscous::new(1.0, 1.0 * 0.04_f64.powi(2)).unwrap();
    let ekf = LogEkf::new(guess, 1.5, Noise::default()).unwrap();
    c.bench_function("learner_update_rls", |b| {
        b.iter(|| {
            let mut e = ekf;
            e.update(black_box(&p), &obs).unwrap();
            e
        })
    });
    let shaped = ekf.with_profile(CProfile::CoulombShape(Layout::Uniform));
    c.bench_function("learner_update_rls_coulomb_profile", |b| {
        b.iter(|| {
            let mut e = shaped;
            e.update(black_box(&p), &obs).unwrap();
            e
        })
    });
    let shifted = ShiftedViscous::new(m, 0.008).unwrap();
    c.bench_function("shifted_viscous_simulate_body_normal", |b| {
        b.iter(|| simulate(&shifted, black_box(&p)).unwrap())
    });
    let sekf = ShiftEkf::new(guess, 1.5, Noise::default()).unwrap();
    c.bench_function("learner_update_rls_shift", |b| {
        b.iter(|| {
            let mut e = sekf;
            e.update(black_box(&p), &obs).unwrap();
            e
        })
    });
    // The pusher's track of the same push, 10 ms samples (as tests/learn_accuracy.rs builds it).
    let track = {
        let c0 = p
            .start
            .transform_point(p.edge.contact_point(p.size, p.offset_m));
        let n = p.edge.inward_normal();
        let (s, co) = p.start.theta_rad.sin_cos();
        let nw = [co * n[0] - s * n[1], s * n[0] + co * n[1]];
        let q0 = [c0[0] - 0.015 * nw[0], c0[1] - 0.015 * nw[1]];
        let steps = (p.duration_s / 0.01).round() as usize;
        PusherTrack {
            points_m: (0..=steps)
                .map(|k| {
                    let t = k as f64 * 0.01;
                    [q0[0] + 0.01 * t * nw[0], q0[1] + 0.01 * t * nw[1]]
                })
                .collect(),
            dt_s: 0.01,
            mu_pusher: 0.2,
            radius_m: 0.015,
        }
    };
    c.bench_function("learner_update_rls_shift_along_track", |b| {
        b.iter(|| {
            let mut e = sekf;
            e.update_along(black_box(&p), &track, &obs).unwrap();
            e
        })
    });
    // The load-shifted Coulomb push and its friction learner along the same track.
    let shifted_patch =
        LoadShifted::grid(p.size.length_m, p.size.width_m, 4, 0.5, 1.0, 0.02).unwrap();
    c.bench_function("load_shifted_simulate_body_normal", |b| {
        b.iter(|| simulate(&shifted_patch, black_box(&p)).unwrap())
    });
    let lls = LearnedLoadShift::new(4, 0.02, Noise::default()).unwrap();
    c.bench_function("learner_update_load_shift_along_track", |b| {
        b.iter(|| {
            let mut e = lls.clone();
            e.update_along(black_box(&p), &track, &obs).unwrap();
            e
        })
    });
    let law = PaperLaw::new(guess);
    c.bench_function("learner_update_paper", |b| {
        b.iter(|| {
            let mut l = law;
            l.update(black_box(&p), &obs).unwrap();
            l
        })
    });
}

criterion_group!(benches, bench_coulomb, bench_viscous_and_learner);
criterion_main!(benches);
