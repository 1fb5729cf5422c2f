//! Criterion benches of the motion models: the Coulomb load for one twist (closed form, far
//! field, the simulator's 4 x 4 support points), the quasi-static push solve (sticking and
//! sliding), one viscous prediction, one learner update.
#![allow(clippy::unwrap_used)]

use criterion::{Criterion, criterion_group, criterion_main};
use slp_hal::PlanarPose;
use slp_planner::{
    BoxSize, CProfile, Contact, ContactMode, CoulombPatch, Edge, Layout, LogEkf, Noise,
    Observation, PaperLaw, Push, PusherMotion, QuasiStatic, Twist, Viscous, simulate,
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
