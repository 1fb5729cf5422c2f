//! The hinged-pair viscous model (`slp_planner::hinged`) against the simulator: the arm pushes
//! one box of the built-in `hinged-pair` along a straight line (resolved-rate control, as in
//! tests/force.rs), and the model, given the true masses and frictions' viscous equivalent,
//! predicts both boxes' final poses. The same pushes on the pushed box alone (the hinge and the
//! other box removed) measure what the single-box viscous model achieves with the same
//! equivalent, which sets the tolerance.
//!
//! Lives in the root crate because slp-planner does not depend on slp-sim. Run with
//! `-- --nocapture` for the numbers.
#![allow(clippy::unwrap_used)]

#[path = "common/arm_push.rs"]
mod arm_push;
use arm_push::{APPROACH_M, Pushed, SPEED_M_S, arm_push};

use slp_hal::PlanarPose;
use slp_planner::hinged::{PairEkf, PairObservation, PairPush};
use slp_planner::{
    BoxSize, CoulombPatch, Edge, HingedPair, Noise, Push, PusherMotion, Viscous, simulate,
};
use slp_sim::SimConfig;
use slp_sim::scenario::Scenario;

/// The viscous equivalent of a scenario box: `alpha1 = mu m g / v`, `c` of the simulator's
/// 4 x 4 support grid.
fn equivalent(b: &slp_sim::scenario::BoxSpec) -> Viscous {
    let patch =
        CoulombPatch::grid(b.size_m[0], b.size_m[1], 4, b.friction, b.mass_kg * 9.81).unwrap();
    let c = patch.equivalent_c_m();
    let a1 = b.friction * b.mass_kg * 9.81 / SPEED_M_S;
    Viscous::new(a1, a1 * c * c).unwrap()
}

fn err(a: &PlanarPose, b: &PlanarPose) -> (f64, f64) {
    let d = slp_hal::math::wrap_angle(a.theta_rad - b.theta_rad);
    ((a.x_m - b.x_m).hypot(a.y_m - b.y_m), d.abs())
}

struct Row {
    pushed: usize,
    pair_err_m: [f64; 2],
    coulomb_eq_err_m: [f64; 2],
    unlimited_err_m: [f64; 2],
    single_err_m: f64,
    naive_err_m: f64,
    push: PairPush,
    after: [PlanarPose; 2],
}

fn max2(a: [f64; 2]) -> f64 {
    a[0].max(a[1])
}

#[test]
fn the_pair_model_predicts_both_boxes_of_the_simulated_hinged_pair() {
    let sc = Scenario::builtin("hinged-pair").unwrap();
    let hinge = sc.hinges[0];
    let r = sc.pusher.radius_m;
    let mu_p = SimConfig::default().pusher_box_friction;
    let params = [equivalent(&sc.boxes[0]), equivalent(&sc.boxes[1])];
    let sizes = [0, 1].map(|i| BoxSize::new(sc.boxes[i].size_m[0], sc.boxes[i].size_m[1]));
    let starts = [sc.boxes[0].start, sc.boxes[1].start];
    let unlimited = HingedPair::from_world_anchor(starts, hinge.anchor_m, sizes, params).unwrap();
    let range = unlimited.bend_range(0.0, 0.0).unwrap();
    let pair = unlimited.with_bend_limits(range);
    let mu_w = [0, 1].map(|i| sc.boxes[i].friction * sc.boxes[i].mass_kg * 9.81);
    let c_eq = [params[0].c_m(), params[1].c_m()];
    // (pushed box, edge, offset, travel past contact)
    let pushes = [
        (0usize, Edge::NegY, 0.0, 0.04),
        (1usize, Edge::NegY, 0.025, 0.04),
        (0usize, Edge::PosY, -0.02, 0.04),
        (1usize, Edge::PosY, 0.0, 0.04),
        (0usize, Edge::NegY, 0.0, 0.015),
        (1usize, Edge::PosY, -0.02, 0.015),
    ];
    let mut rows = Vec::new();
    for (pushed, edge, u, travel) in pushes {
        let b = sc.boxes[pushed];
        let size = sizes[pushed];
        let n_world = {
            let n = edge.inward_normal();
            let (s, c) = b.start.theta_rad.sin_cos();
            [c * n[0] - s * n[1], s * n[0] + c * n[1]]
        };
        let contact = b.start.transform_point(edge.contact_point(size, u));
        let from = [
            contact[0] - (r + APPROACH_M) * n_world[0],
            contact[1] - (r + APPROACH_M) * n_world[1],
        ];
        let motion = PusherMotion::WorldStraight {
            velocity_m_s: [SPEED_M_S * n_world[0], SPEED_M_S * n_world[1]],
            mu_pusher: mu_p,
        };
        // The pair in the simulator.
        let Pushed { before, after, .. } = arm_push(
            &sc,
            &SimConfig::default(),
            from,
            n_world,
            APPROACH_M + travel,
        );
        let after = [after[0], after[1]];
        let push = PairPush {
            start: [before[0], before[1]],
            pushed,
            edge,
            offset_m: u,
            motion,
            duration_s: travel / SPEED_M_S,
            pusher_radius_m: r,
        };
        let errs = |m: &HingedPair| {
            let out = m.simulate(&push).unwrap();
            [0, 1].map(|i| err(&out.poses[i], &after[i]).0)
        };
        let pred = pair.simulate(&push).unwrap();
        let coulomb = pair.coulomb_equivalent(&push, mu_w, c_eq, 4).unwrap();
        let coulomb_bend = coulomb.simulate(&push).unwrap().bend_rad;
        // The pushed box alone in the simulator and the single-box model.
        let mut alone = sc.clone();
        alone.boxes = vec![b];
        alone.hinges.clear();
        let Pushed {
            before: b1,
            after: a1,
            ..
        } = arm_push(
            &alone,
            &SimConfig::default(),
            from,
            n_world,
            APPROACH_M + travel,
        );
        let single = Push {
            start: b1[0],
            ..push.single(&pair)
        };
        let single_pred = simulate(&params[pushed], &single).unwrap().pose;
        let (es, esr) = err(&single_pred, &a1[0]);
        // The naive prediction: the pushed box as if it were alone, the other box still.
        let naive = simulate(&params[pushed], &push.single(&pair)).unwrap().pose;
        let naive_err = err(&naive, &after[pushed])
            .0
            .max(err(&before[1 - pushed], &after[1 - pushed]).0);
        let row = Row {
            pushed,
            pair_err_m: errs(&pair),
            coulomb_eq_err_m: errs(&coulomb),
            unlimited_err_m: errs(&unlimited),
            single_err_m: es,
            naive_err_m: naive_err,
            push,
            after,
        };
        println!(
            "push box {pushed} {edge:?} u {u:+.3} for {:.0} mm: sim moved boxes {:.1} / {:.1} mm, bend {:+.3} -> {:+.3} rad (model {:+.3}, Coulomb-equivalent {:+.3}); \
             errors (box 0 / box 1, mm): pair {:.1} / {:.1}, Coulomb-equivalent pair {:.1} / {:.1}, without the bend limits {:.1} / {:.1}; \
             single-box model on the lone box {:.1} mm {:.3} rad; naive (alone, other still) {:.1} mm",
            travel * 1e3,
            err(&before[0], &after[0]).0 * 1e3,
            err(&before[1], &after[1]).0 * 1e3,
            before[1].theta_rad - before[0].theta_rad,
            after[1].theta_rad - after[0].theta_rad,
            pred.bend_rad,
            coulomb_bend,
            row.pair_err_m[0] * 1e3,
            row.pair_err_m[1] * 1e3,
            row.coulomb_eq_err_m[0] * 1e3,
            row.coulomb_eq_err_m[1] * 1e3,
            row.unlimited_err_m[0] * 1e3,
            row.unlimited_err_m[1] * 1e3,
            es * 1e3,
            esr,
            naive_err * 1e3,
        );
        rows.push(row);
    }
    let worst = |f: &dyn Fn(&Row) -> f64| rows.iter().map(f).fold(0.0, f64::max);
    let mean = |f: &dyn Fn(&Row) -> f64| rows.iter().map(f).sum::<f64>() / rows.len() as f64;
    let w_pair = worst(&|r| max2(r.pair_err_m));
    let w_coul = worst(&|r| max2(r.coulomb_eq_err_m));
    let w_unl = worst(&|r| max2(r.unlimited_err_m));
    let w_single = worst(&|r| r.single_err_m);
    let w_naive = worst(&|r| r.naive_err_m);
    println!(
        "worst (mean) position error over both boxes: pair {:.1} ({:.1}) mm, Coulomb-equivalent pair {:.1} ({:.1}) mm, \
         pair without limits {:.1} ({:.1}) mm; single-box model on a lone box {:.1} ({:.1}) mm; naive {:.1} ({:.1}) mm",
        w_pair * 1e3,
        mean(&|r| max2(r.pair_err_m)) * 1e3,
        w_coul * 1e3,
        mean(&|r| max2(r.coulomb_eq_err_m)) * 1e3,
        w_unl * 1e3,
        mean(&|r| max2(r.unlimited_err_m)) * 1e3,
        w_single * 1e3,
        mean(&|r| r.single_err_m) * 1e3,
        w_naive * 1e3,
        mean(&|r| r.naive_err_m) * 1e3,
    );
    // The learning hook on the simulator's outcomes: learn the pair from all pushes but one
    // (both boxes' final poses, no force), predict the one left out.
    let mut before_learning = 0.0f64;
    let mut after_learning = 0.0f64;
    for k in 0..rows.len() {
        let mut ekf = PairEkf::new(pair, 1.0, Noise::default()).unwrap();
        for (j, r) in rows.iter().enumerate() {
            if j != k {
                ekf.update(
                    &r.push,
                    &PairObservation {
                        poses: r.after,
                        mean_force_n: None,
                    },
                )
                .unwrap();
            }
        }
        let out = ekf.predict(&rows[k].push).unwrap();
        let e = max2([0, 1].map(|i| err(&out.poses[i], &rows[k].after[i]).0));
        println!(
            "leave-one-out push {k} (box {}): error {:.1} mm before learning, {:.1} mm after; learned {:?}",
            rows[k].pushed,
            max2(rows[k].pair_err_m) * 1e3,
            e * 1e3,
            ekf.estimate()
        );
        before_learning += max2(rows[k].pair_err_m);
        after_learning += e;
    }
    println!(
        "leave-one-out mean error: {:.1} mm with the equivalent, {:.1} mm learned",
        before_learning / rows.len() as f64 * 1e3,
        after_learning / rows.len() as f64 * 1e3
    );
    // The same with speed scaling (the Coulomb boxes' friction load and c learned, each box's
    // damping scaled by its own speed), from a wrong guess: mu 0.6 and 0.25 (truth 0.4 for
    // both), c 20 % short.
    let guess = pair
        .with_params([0, 1].map(|i| {
            let mu = [0.6, 0.25][i];
            let (a1, c) = (mu * sc.boxes[i].mass_kg * 9.81, 0.8 * c_eq[i]);
            Viscous::new(a1, a1 * c * c).unwrap()
        }))
        .unwrap();
    let scaled0 = PairEkf::new(guess, 1.0, Noise::default())
        .unwrap()
        .with_speed_scaling(true);
    let (mut guess_err, mut learned_err) = (0.0, 0.0);
    for k in 0..rows.len() {
        let mut ekf = scaled0;
        for (j, r) in rows.iter().enumerate() {
            if j != k {
                ekf.update(
                    &r.push,
                    &PairObservation {
                        poses: r.after,
                        mean_force_n: None,
                    },
                )
                .unwrap();
            }
        }
        let e = |f: &PairEkf| {
            let out = f.predict(&rows[k].push).unwrap();
            max2([0, 1].map(|i| err(&out.poses[i], &rows[k].after[i]).0))
        };
        let est = ekf.estimate();
        println!(
            "speed-scaled leave-one-out push {k}: guess {:.1} mm, learned {:.1} mm (c {:.4} / {:.4} m, truth-equivalent {:.4} / {:.4}; mu W ratio {:.3}, truth {:.3})",
            e(&scaled0) * 1e3,
            e(&ekf) * 1e3,
            est.c_m[0],
            est.c_m[1],
            c_eq[0],
            c_eq[1],
            est.alpha1_ratio,
            mu_w[1] / mu_w[0]
        );
        guess_err += e(&scaled0);
        learned_err += e(&ekf);
    }
    let n = rows.len() as f64;
    println!(
        "speed-scaled leave-one-out mean error: guess {:.1} mm, learned {:.1} mm (truth-equivalent {:.1} mm)",
        guess_err / n * 1e3,
        learned_err / n * 1e3,
        mean(&|r| max2(r.coulomb_eq_err_m)) * 1e3
    );
    // The hinge-aware model must beat ignoring the hinge on every push, and the bend limits
    // must help where the simulated boxes touched.
    for r in &rows {
        assert!(
            max2(r.pair_err_m) < r.naive_err_m,
            "push of box {}: pair {} m vs naive {} m",
            r.pushed,
            max2(r.pair_err_m),
            r.naive_err_m
        );
    }
    assert!(
        w_pair < w_unl,
        "the bend limits must help: {w_pair} vs {w_unl}"
    );
    // The speed-scaled (Coulomb-equivalent) pair is as good as the single-box model is on a lone
    // box: its worst error within the single-box model's worst plus 1 mm.
    assert!(
        w_coul < w_single + 1e-3,
        "Coulomb-equivalent pair {w_coul} m vs single box {w_single} m"
    );
    assert!(
        learned_err < guess_err,
        "learning must improve on the guess"
    );
}
