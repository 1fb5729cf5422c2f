//! What the planner's reach costs (`cargo bench --bench reach`): building `IkReach` (the IK over
//! the table's ring of headings), a reach query on 8 cm pushes over the three-boxes table with
//! a cold and a warm memo, a query refused by the ring alone, and `slp gen`'s generator, which
//! asks the reach of every box it draws. Prints figures; asserts nothing about time.
#![allow(clippy::unwrap_used, missing_docs)]

use std::time::Instant;

use slp::cli::generate::{BoxRange, GenConfig, generate};
use slp::runtime::reach::{IkReach, RING_HEADINGS_RAD, reach_ring};
use slp_control::RobotModel;
use slp_hal::math::SplitMix64;
use slp_planner::Reach;

const QUERIES: u32 = 2000;

fn main() {
    let model = RobotModel::lwa3()
        .unwrap()
        .with_pusher_radius(0.015)
        .unwrap();
    let t = Instant::now();
    let r = IkReach::new(&model, 7);
    println!("IkReach::new: {:?}, ring {:?}", t.elapsed(), r.ring());
    for h in RING_HEADINGS_RAD {
        println!("heading {h}: {:?}", reach_ring(&r, &[h]));
    }
    let mut rng = SplitMix64::new(12345);
    let paths: Vec<Vec<[f64; 2]>> = (0..QUERIES)
        .map(|_| {
            let (px, py) = (rng.range(0.2, 0.7), rng.range(-0.35, 0.35));
            let a = rng.range(0.0, std::f64::consts::TAU);
            vec![[px, py], [px + 0.08 * a.cos(), py + 0.08 * a.sin()]]
        })
        .collect();
    let t = Instant::now();
    let n_ok = paths.iter().filter(|p| r.reachable(p)).count();
    let cold = t.elapsed() / QUERIES;
    let t = Instant::now();
    let _ = paths.iter().filter(|p| r.reachable(p)).count();
    let warm = t.elapsed() / QUERIES;
    let far: Vec<Vec<[f64; 2]>> = (0..QUERIES)
        .map(|k| vec![[0.9 + 1e-4 * f64::from(k), 0.0]])
        .collect();
    let t = Instant::now();
    let _ = far.iter().filter(|p| r.reachable(p)).count();
    let refused = t.elapsed() / QUERIES;
    println!(
        "8 cm paths: {n_ok}/{QUERIES} reachable; {cold:?}/call cold memo, {warm:?}/call warm; {refused:?}/call refused by the ring"
    );
    let t = Instant::now();
    let g = generate(&GenConfig {
        count: 50,
        boxes: BoxRange { min: 1, max: 4 },
        seed: 1,
        hinges: 0,
    })
    .unwrap();
    println!(
        "generate 50 x 1..4 boxes: {:?} ({} files)",
        t.elapsed(),
        g.len()
    );
}
