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
    // A closed loop at push height, ~5 cm/s, so the reference moves ~50 um per tick (more than
    // the IK tolerance: every tick iterates) and time can wrap without a jump.
    let pts = [
        (p0.x, p0.y, p0.z),
        (0.50, 0.05, 0.03),
        (0.50, 0.20, 0.03),
        (0.40, 0.20, 0.03),
        (p0.x, p0.y, p0.z),
    ];
    let mut wps = Vec::new();
    let mut t = 0.0;
    for (i, p) in pts.iter().enumerate() {
        if i > 0 {
            let q = pts[i - 1];
            t += ((p.0 - q.0).powi(2) + (p.1 - q.1).powi(2) + (p.2 - q.2).powi(2)).sqrt() * 1.5
                / 0.05;
        }
        wps.push(w(p.0, p.1, p.2, t));
    }
    let traj = Trajectory::new(1, &wps).unwrap();
    let cfg = ControllerConfig::default();
    let checked = check_trajectory(&ik, &cfg, traj, &q0).unwrap();
    let period_ticks = (checked.report.duration_s * 1e3) as u64 - 1;
    let mut ctl = Controller::new(ik, cfg, &q0);
    let mut input = StepInput::default();
    input.state.q_rad = q0;
    ctl.start(&checked, 0, &input.state).unwrap();
    let mut out = StepOutput::default();
    let mut k = 0u64;
    c.bench_function("controller_step_tracking", |b| {
        b.iter(|| {
            k = (k + 1) % period_ticks;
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
