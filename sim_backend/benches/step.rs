//! Time of one lockstep physics step: the LWA3 multibody and the three boxes of the built-in
//! `three-boxes` scenario, with the arm moving.
#![allow(missing_docs, clippy::unwrap_used)]

use criterion::{Criterion, criterion_group, criterion_main};
use slp_control::RobotModel;
use slp_hal::JointVec;
use slp_sim::scenario::Scenario;
use slp_sim::{Sim, SimConfig};

fn step(c: &mut Criterion) {
    let model = RobotModel::lwa3().unwrap();
    for name in ["one-box", "three-boxes"] {
        let scenario = Scenario::builtin(name).unwrap();
        let q0 = JointVec::from_column_slice(&[0.3, 0.8, 0.2, -1.0, 0.1, 0.7, 0.0]);
        let mut sim = Sim::new(&model, &scenario, &SimConfig::default(), &q0).unwrap();
        let mut k = 0u64;
        c.bench_function(&format!("sim_step_arm_{name}"), |b| {
            b.iter(|| {
                // A slow back-and-forth on every joint, so the servo and the solver work.
                let s = if (k / 2000).is_multiple_of(2) {
                    0.1
                } else {
                    -0.1
                };
                k += 1;
                sim.step(&JointVec::from_element(s));
            });
        });
    }
}

criterion_group!(benches, step);
criterion_main!(benches);
