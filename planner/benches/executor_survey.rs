//! Survey: the executor over 40 seeded Coulomb worlds (`tests/common/coulomb_world.rs`: the
//! planner crate's reference physics with camera noise, half of them with a force estimate),
//! planning `three-boxes`, with each of the `rls` and `paper` estimators: successes, pushes and
//! replans (median, 90th percentile, maximum), the worst true final error, and the error of the
//! learned `c` against the Coulomb-equivalent one.
//!
//! `cargo bench -p slp-planner --bench executor_survey`. Prints figures; asserts nothing.
#![allow(clippy::unwrap_used)]

#[path = "../tests/common/mod.rs"]
mod common;
#[path = "../tests/common/coulomb_world.rs"]
mod coulomb_world;
use common::three_boxes;
use coulomb_world::coulomb_world;

use slp_planner::{Annulus, ExecConfig, Executor};

const REACH: Annulus = Annulus {
    inner_m: 0.2,
    outer_m: 0.78,
};

fn main() {
    let task = three_boxes();
    for estimator in [
        slp_planner::EstimatorKind::Rls,
        slp_planner::EstimatorKind::Paper,
    ] {
        let (mut ok, mut pushes, mut replans, mut worst_mm, mut c_err) =
            (0, Vec::new(), Vec::new(), 0.0_f64, Vec::new());
        let seeds = 40u64;
        for seed in 0..seeds {
            let mut w = coulomb_world(seed, seed % 2 == 0);
            let cfg = ExecConfig {
                rrt: slp_planner::RrtConfig {
                    seed,
                    ..Default::default()
                },
                estimator,
                ..ExecConfig::default()
            };
            let r = Executor::builder(&task, &REACH)
                .config(&cfg)
                .build()
                .run(&mut w, |_| {});
            if r.success {
                ok += 1;
                pushes.push(r.pushes);
                replans.push(r.replans);
                for (i, p) in w.truth.iter().enumerate() {
                    let (e, _) = slp_planner::pose_error(p, &task.goal[i], task.sizes[i]);
                    worst_mm = worst_mm.max(e * 1e3);
                }
            } else {
                eprintln!("seed {seed}: {:?}", r.reason);
            }
            for (b, phys) in r.boxes.iter().zip(&w.physics) {
                let s = task.sizes[b.id];
                let c_eq = phys
                    .patch(s.length_m, s.width_m)
                    .expect("patch")
                    .equivalent_c_m();
                c_err.push(100.0 * (b.c_m - c_eq).abs() / c_eq);
            }
        }
        pushes.sort_unstable();
        replans.sort_unstable();
        c_err.sort_by(f64::total_cmp);
        let q = |v: &[u32], f: f64| {
            v.get(((v.len() as f64 - 1.0) * f) as usize)
                .copied()
                .unwrap_or(0)
        };
        println!(
            "{estimator:?}: {ok}/{seeds} succeeded; pushes p50 {} p90 {} max {}; replans p50 {} p90 {} max {}; worst true final error {worst_mm:.1} mm; c error p50 {:.1} % p90 {:.1} % max {:.1} %",
            q(&pushes, 0.5),
            q(&pushes, 0.9),
            q(&pushes, 1.0),
            q(&replans, 0.5),
            q(&replans, 0.9),
            q(&replans, 1.0),
            c_err[c_err.len() / 2],
            c_err[c_err.len() * 9 / 10],
            c_err[c_err.len() - 1],
        );
    }
}
