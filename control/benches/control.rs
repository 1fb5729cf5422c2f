//! Criterion benches of the control tick: `Controller::step` while tracking a push trajectory
//! (interpolate, warm-started IK, feed-forward, PD, FK of the measured joints), and the PD loop
//! alone.
#![allow(clippy::unwrap_used)]

use criterion::{Criterion, criterion_group, criterion_main};
use slp_control::controller::{ControllerConfig, StepInput, StepOutput, check_trajectory};
use slp_control::ik::{IkConfig, IkSolver, IkTarget};
use slp_control::kinematics::Kinematics;
use slp_control::{Controller, PdGains, PdLoop, RobotModel, Trajectory};
use slp_hal::{CartesianWaypoint, JointVec};
use std::hint::black_box;

fn bench_step(c: &mut Criterion) {
    let model = RobotModel::lwa3().unwrap();
    let ik = IkSolver::new(Kinematics::new(&model), IkConfig::default());
    let q0 = ik
        .solve_global(
            &IkTarget::at(nalgebra::Vector3::new(0.40, 0.05, 0.10)),
            None,
        )
        .unwrap()
        .q;
    let p0 = ik.kinematics().pusher_position(&q0);
    let w = |x: f64, y: f64, z: f64, t: f64| CartesianWaypoint {
        x_m: x,
        y_m: y,
        z_m: z,
        yaw_rad: 0.0,
        t_s: t,
    };
    // A long, slow push so every benchmarked tick is mid-trajectory.
    let traj =
        Trajectory::new(1, &[w(p0.x, p0.y, p0.z, 0.0), w(0.60, 0.10, 0.03, 1000.0)]).unwrap();
    let cfg = ControllerConfig::default();
    let checked = check_trajectory(&ik, &cfg, traj, &q0).unwrap();
    let mut ctl = Controller::new(ik, cfg, &q0);
    let mut input = StepInput::default();
    input.state.q_rad = q0;
    ctl.start(&checked, 0, &input.state).unwrap();
    let mut out = StepOutput::default();
    let mut k = 0u64;
    c.bench_function("controller_step_tracking", |b| {
        b.iter(|| {
            k += 1;
            input.now_ns = k * 1_000_000;
            ctl.step(black_box(&input), &mut out);
            input.state.q_rad += out.command.qd_rad_s * 1e-3;
            input.state.qd_rad_s = out.command.qd_rad_s;
            black_box(&out);
        });
    });

    let pd = PdLoop::new(PdGains::default(), JointVec::repeat(2.0));
    let (a, b_, q, qd) = (
        JointVec::repeat(0.1),
        JointVec::repeat(0.2),
        JointVec::repeat(0.05),
        JointVec::zeros(),
    );
    c.bench_function("pd_step", |b| {
        b.iter(|| black_box(pd.step(black_box(&a), &b_, &q, &qd)))
    });
}

criterion_group!(benches, bench_step);
criterion_main!(benches);
