//! Kinematics and IK timings: FK, Jacobian, one warm-started control tick of `solve_local`, and
//! a cold `solve_global`.
#![allow(clippy::unwrap_used)]

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Vector3;
use slp_control::kinematics::{ChainFrames, Kinematics};
use slp_control::{IkConfig, IkSolver, IkTarget, RobotModel};
use slp_hal::JointVec;

fn bench(c: &mut Criterion) {
    let kin = Kinematics::new(&RobotModel::lwa3().unwrap());
    let solver = IkSolver::new(kin.clone(), IkConfig::default());
    let q = JointVec::from_column_slice(&[0.3, 0.7, -0.2, 1.5, 0.1, 0.9, -0.4]);
    let mut frames = ChainFrames::default();

    c.bench_function("fk_forward_all_frames", |b| {
        b.iter(|| kin.forward(black_box(&q), &mut frames));
    });
    c.bench_function("fk_pusher_pose", |b| {
        b.iter(|| kin.pusher_pose(black_box(&q)));
    });
    c.bench_function("jacobian_6x7", |b| b.iter(|| kin.jacobian(black_box(&q))));
    c.bench_function("position_jacobian_3x7", |b| {
        b.iter(|| kin.position_jacobian(black_box(&q)));
    });

    // One control tick: the previous tick's solution, the target 1 mm further along.
    let start = IkTarget::at(Vector3::new(0.45, -0.1, 0.02));
    let q0 = solver.solve_global(&start, None).unwrap().q;
    let next = IkTarget {
        position_m: start.position_m + Vector3::new(0.0, 1e-3, 0.0),
        yaw_rad: Some(0.0),
    };
    c.bench_function("ik_solve_local_1mm_tick", |b| {
        b.iter(|| solver.solve_local(black_box(&next), black_box(&q0), 3));
    });
    c.bench_function("ik_joint_velocity", |b| {
        b.iter(|| solver.joint_velocity(black_box(&q0), black_box(&Vector3::new(0.05, 0.0, 0.0))));
    });
    let cold = IkTarget::at(Vector3::new(0.35, 0.25, 0.02));
    c.bench_function("ik_solve_global_cold", |b| {
        b.iter(|| solver.solve_global(black_box(&cold), None));
    });
    c.bench_function("ik_solve_global_hint", |b| {
        b.iter(|| solver.solve_global(black_box(&cold), Some(&q0)));
    });
    let edge = IkTarget::at(Vector3::new(0.8, 0.1, 0.02));
    c.bench_function("ik_solve_global_reach_edge", |b| {
        b.iter(|| solver.solve_global(black_box(&edge), None));
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
