//! Criterion benches of the planner: the three-boxes scenario planned from scratch (one seed),
//! one steering call, and one pusher path.
#![allow(clippy::unwrap_used)]

#[path = "../tests/common/mod.rs"]
mod common;
use common::three_boxes;

use criterion::{Criterion, criterion_group, criterion_main};
use slp_planner::{
    Annulus, Edge, PlanStats, PlanningModel, Push, PusherMotion, RrtConfig, Viscous, plan,
    pusher_path, steer,
};
use std::hint::black_box;

fn bench_plan(c: &mut Criterion) {
    let p = three_boxes();
    let models = vec![PlanningModel::fixed(Viscous::new(200.0, 0.3).unwrap()); 3];
    let reach = Annulus {
        inner_m: 0.2,
        outer_m: 0.78,
    };
    let cfg = RrtConfig::default();
    c.bench_function("rrt_plan_three_boxes_seed1", |b| {
        b.iter(|| plan(black_box(&p), &models, &reach, &cfg).unwrap())
    });
    c.bench_function("rrt_steer_one_box", |b| {
        b.iter(|| {
            let mut stats = PlanStats::default();
            steer(
                &p,
                &models,
                &reach,
                black_box(&p.start),
                0,
                &p.goal[0],
                &cfg,
                &mut stats,
            )
            .unwrap()
        })
    });
    let push = Push {
        start: p.start[0],
        size: p.sizes[0],
        edge: Edge::NegY,
        offset_m: 0.01,
        motion: PusherMotion::BodyNormal { speed_m_s: 0.02 },
        duration_s: 2.0,
        pusher_radius_m: 0.015,
    };
    c.bench_function("rrt_pusher_path_5", |b| {
        b.iter(|| pusher_path(&models[0], black_box(&push), 0.015, 5).unwrap())
    });
}

criterion_group!(benches, bench_plan);
criterion_main!(benches);
