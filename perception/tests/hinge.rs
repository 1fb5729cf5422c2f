//! Hinge detection against independent truth: motions generated here (two boxes joined at a known
//! anchor, free boxes pushed independently, a glued pair), seen through camera noise of 1 mm and
//! 0.5 degrees, and the detector's decisions and anchors compared with what was generated.

use std::f64::consts::PI;

use slp_hal::PlanarPose;
use slp_perception::hinge::{Configuration, HingeConfig, HingeDetector, JointModel};

/// SplitMix64: a small deterministic generator (the crate has no `rand` dependency).
struct Rng(u64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }
    fn sign(&mut self) -> f64 {
        if self.uniform() < 0.5 { -1.0 } else { 1.0 }
    }
    fn normal(&mut self) -> f64 {
        let u = self.uniform().max(1e-300);
        let v = self.uniform();
        (-2.0 * u.ln()).sqrt() * (2.0 * PI * v).cos()
    }
    /// A point within `r` of `p`.
    fn near(&mut self, p: [f64; 2], r: f64) -> [f64; 2] {
        [p[0] + self.range(-r, r), p[1] + self.range(-r, r)]
    }
}

const POS_SIGMA_M: f64 = 0.001;
const ANGLE_SIGMA_RAD: f64 = 0.5 * PI / 180.0;

/// `p` turned by `dth` about the world point `centre`, then translated by `t`.
fn moved(p: PlanarPose, centre: [f64; 2], dth: f64, t: [f64; 2]) -> PlanarPose {
    let (s, c) = dth.sin_cos();
    let (dx, dy) = (p.x_m - centre[0], p.y_m - centre[1]);
    PlanarPose::new(
        centre[0] + c * dx - s * dy + t[0],
        centre[1] + s * dx + c * dy + t[1],
        p.theta_rad + dth,
    )
}

fn noisy(p: PlanarPose, rng: &mut Rng) -> PlanarPose {
    PlanarPose::new(
        p.x_m + POS_SIGMA_M * rng.normal(),
        p.y_m + POS_SIGMA_M * rng.normal(),
        p.theta_rad + ANGLE_SIGMA_RAD * rng.normal(),
    )
}

/// A generated run: true poses per frame, and the true hinge (anchor in a's and b's axes).
struct Run {
    truth: Vec<[PlanarPose; 2]>,
    hinge: Option<[[f64; 2]; 2]>,
}

impl Run {
    fn observed(&self, rng: &mut Rng) -> Vec<Configuration> {
        self.truth
            .iter()
            .enumerate()
            .map(|(k, ps)| Configuration {
                stamp_ns: 1_000_000 * k as u64,
                poses: ps.iter().map(|&p| Some(noisy(p, rng))).collect(),
            })
            .collect()
    }

    /// The true anchor in the world at the last frame.
    fn anchor_world(&self) -> Option<[f64; 2]> {
        let [c_a, _] = self.hinge?;
        self.truth.last().map(|ps| ps[0].transform_point(c_a))
    }
}

/// Box b's pose such that `c_b` (in b) sits on `c_a` (in a), with relative angle `phi`.
fn hinged_b(a: PlanarPose, c_a: [f64; 2], c_b: [f64; 2], phi: f64) -> PlanarPose {
    let w = a.transform_point(c_a);
    let th = a.theta_rad + phi;
    let (s, c) = th.sin_cos();
    PlanarPose::new(
        w[0] - (c * c_b[0] - s * c_b[1]),
        w[1] - (s * c_b[0] + c * c_b[1]),
        th,
    )
}

fn start_a(rng: &mut Rng) -> PlanarPose {
    PlanarPose::new(
        rng.range(0.3, 0.5),
        rng.range(-0.1, 0.1),
        rng.range(-PI, PI),
    )
}

/// A random rigid push of the pair: a turn of up to 30 degrees about a point near the pair's
/// middle and a shift of up to 3 cm.
fn push_pair(ps: [PlanarPose; 2], rng: &mut Rng) -> [PlanarPose; 2] {
    let mid = [(ps[0].x_m + ps[1].x_m) / 2.0, (ps[0].y_m + ps[1].y_m) / 2.0];
    let centre = rng.near(mid, 0.05);
    let dth = rng.range(-30f64, 30.0).to_radians();
    let t = [rng.range(-0.03, 0.03), rng.range(-0.03, 0.03)];
    ps.map(|p| moved(p, centre, dth, t))
}

/// Two boxes joined at a known anchor; every change pushes the pair rigidly and bends the hinge
/// by 5 to 20 degrees (either box turning about the anchor), within +-60 degrees.
fn hinged(rng: &mut Rng, changes: usize) -> Run {
    hinged_with(rng, changes, [5.0, 20.0])
}

/// [`hinged`] with bends of 15 to 40 degrees.
fn hinged_large(rng: &mut Rng, changes: usize) -> Run {
    hinged_with(rng, changes, [15.0, 40.0])
}

fn hinged_with(rng: &mut Rng, changes: usize, bend_deg: [f64; 2]) -> Run {
    let c_a = [0.04 + rng.range(-0.005, 0.005), rng.range(-0.01, 0.01)];
    let c_b = [-0.045 + rng.range(-0.005, 0.005), rng.range(-0.01, 0.01)];
    let a = start_a(rng);
    let mut phi = rng.range(-0.3, 0.3);
    let mut ps = [a, hinged_b(a, c_a, c_b, phi)];
    let mut truth = vec![ps];
    for _ in 0..changes {
        let mut dphi = rng.sign() * rng.range(bend_deg[0], bend_deg[1]).to_radians();
        if (phi + dphi).abs() > 60f64.to_radians() {
            dphi = -dphi;
        }
        phi += dphi;
        let w = ps[0].transform_point(c_a);
        if rng.uniform() < 0.5 {
            ps[1] = moved(ps[1], w, dphi, [0.0; 2]);
        } else {
            ps[0] = moved(ps[0], w, -dphi, [0.0; 2]);
        }
        ps = push_pair(ps, rng);
        truth.push(ps);
    }
    Run {
        truth,
        hinge: Some([c_a, c_b]),
    }
}

/// A glued pair pushed around rigidly.
fn glued(rng: &mut Rng, changes: usize) -> Run {
    let a = start_a(rng);
    let b = PlanarPose::new(0.0, 0.0, 0.0);
    let off = [rng.range(0.07, 0.1), rng.range(-0.02, 0.02)];
    let b = PlanarPose::new(
        a.transform_point(off)[0],
        a.transform_point(off)[1],
        a.theta_rad + rng.range(-0.3, 0.3) + b.theta_rad,
    );
    let mut ps = [a, b];
    let mut truth = vec![ps];
    for _ in 0..changes {
        ps = push_pair(ps, rng);
        truth.push(ps);
    }
    Run { truth, hinge: None }
}

/// A push of one box alone: a turn of 5 to 25 degrees (or none, with probability `p_straight`)
/// about a point within `reach` of its centre (where the pusher turned it), and a shift.
fn push_alone(p: PlanarPose, rng: &mut Rng, reach: f64, shift: f64, p_straight: f64) -> PlanarPose {
    let dth = if rng.uniform() < p_straight {
        0.0
    } else {
        rng.sign() * rng.range(5f64, 25.0).to_radians()
    };
    let centre = rng.near([p.x_m, p.y_m], reach);
    let t = [rng.range(-shift, shift), rng.range(-shift, shift)];
    moved(p, centre, dth, t)
}

fn neighbours(rng: &mut Rng) -> [PlanarPose; 2] {
    let a = start_a(rng);
    let w = a.transform_point([rng.range(0.08, 0.1), rng.range(-0.02, 0.02)]);
    [a, PlanarPose::new(w[0], w[1], rng.range(-PI, PI))]
}

/// Free boxes, each pushed or not independently (at least one per change).
fn free_independent(rng: &mut Rng, changes: usize) -> Run {
    let mut ps = neighbours(rng);
    let mut truth = vec![ps];
    for _ in 0..changes {
        let which = (rng.uniform() < 0.5, rng.uniform() < 0.5);
        let (pa, pb) = match which {
            (false, false) => (rng.uniform() < 0.5, true),
            w => w,
        };
        if pa {
            ps[0] = push_alone(ps[0], rng, 0.06, 0.02, 0.3);
        }
        if pb {
            ps[1] = push_alone(ps[1], rng, 0.06, 0.02, 0.3);
        }
        truth.push(ps);
    }
    Run { truth, hinge: None }
}

/// One box static, the other turned beside it each change about where the pusher turned it.
fn free_static_and_rotating(rng: &mut Rng, changes: usize) -> Run {
    let mut ps = neighbours(rng);
    let mut truth = vec![ps];
    for _ in 0..changes {
        ps[1] = push_alone(ps[1], rng, 0.05, 0.01, 0.0);
        truth.push(ps);
    }
    Run { truth, hinge: None }
}

/// Both boxes turned each change, each about its own pusher's point, next to each other.
fn free_both_rotating(rng: &mut Rng, changes: usize) -> Run {
    let mut ps = neighbours(rng);
    let mut truth = vec![ps];
    for _ in 0..changes {
        ps[0] = push_alone(ps[0], rng, 0.05, 0.0, 0.0);
        ps[1] = push_alone(ps[1], rng, 0.05, 0.0, 0.0);
        truth.push(ps);
    }
    Run { truth, hinge: None }
}

/// The boxes' footprint in the generated runs, `[length, breadth]`.
const BOX_SIZE_M: [f64; 2] = [0.08, 0.05];

fn detect(obs: &[Configuration], config: HingeConfig) -> HingeDetector {
    let mut det = HingeDetector::new(2, config);
    det.extend(obs);
    det
}

fn detect_sized(obs: &[Configuration], config: HingeConfig) -> HingeDetector {
    let mut det = HingeDetector::new(2, config);
    det.set_box_size(0, BOX_SIZE_M);
    det.set_box_size(1, BOX_SIZE_M);
    det.extend(obs);
    det
}

fn dist(p: [f64; 2], q: [f64; 2]) -> f64 {
    (p[0] - q[0]).hypot(p[1] - q[1])
}

/// Outcome of one seed under both rules.
struct Outcome {
    model_right: bool,
    model_error_m: f64,
    paper_right: bool,
    paper_error_m: f64,
}

fn judge(run: &Run, det: &HingeDetector) -> Outcome {
    let hinges = det.hinges();
    let paper = det.paper_joint(0, 1).expect("pair (0, 1)");
    match (run.hinge, run.anchor_world()) {
        (Some([c_a, _]), Some(w)) => {
            let model_error_m = hinges.first().map_or(f64::NAN, |h| dist(h.anchor, w));
            let paper_error_m = if paper.joint {
                dist(paper.mean_m, c_a)
            } else {
                f64::NAN
            };
            Outcome {
                model_right: hinges.len() == 1 && model_error_m < 0.01,
                model_error_m,
                paper_right: paper.joint && paper_error_m < 0.01,
                paper_error_m,
            }
        }
        _ => Outcome {
            model_right: hinges.is_empty(),
            model_error_m: f64::NAN,
            paper_right: !paper.joint,
            paper_error_m: f64::NAN,
        },
    }
}

struct Rates {
    model: f64,
    paper: f64,
    model_err_median_m: f64,
    model_err_max_m: f64,
    paper_err_median_m: f64,
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn rates(
    generate: fn(&mut Rng, usize) -> Run,
    changes: usize,
    config: HingeConfig,
    sized: bool,
) -> Rates {
    let seeds = 100;
    let (mut model, mut paper) = (0, 0);
    let (mut me, mut pe) = (Vec::new(), Vec::new());
    for seed in 0..seeds {
        let mut rng = Rng(0x5EED_0000 + seed);
        let run = generate(&mut rng, changes);
        let obs = run.observed(&mut rng);
        let det = if sized {
            detect_sized(&obs, config)
        } else {
            detect(&obs, config)
        };
        let o = judge(&run, &det);
        model += usize::from(o.model_right);
        paper += usize::from(o.paper_right);
        if o.model_error_m.is_finite() {
            me.push(o.model_error_m);
        }
        if o.paper_error_m.is_finite() {
            pe.push(o.paper_error_m);
        }
    }
    let max = me.iter().copied().fold(f64::NAN, f64::max);
    Rates {
        model: model as f64 / seeds as f64,
        paper: paper as f64 / seeds as f64,
        model_err_median_m: median(&mut me),
        model_err_max_m: max,
        paper_err_median_m: median(&mut pe),
    }
}

type Case = (&'static str, fn(&mut Rng, usize) -> Run);

const CASES: [Case; 6] = [
    ("hinged", hinged),
    ("hinged, large bends", hinged_large),
    ("glued", glued),
    ("free independent", free_independent),
    ("free static + rotating", free_static_and_rotating),
    ("free both rotating", free_both_rotating),
];

/// The rates over 100 seeds for every case (printed with `--nocapture`), and the floors the
/// model comparison must keep.
#[test]
fn decision_rates_over_100_seeds() {
    let cfg = HingeConfig::default();
    println!(
        "{:<24} {:>7} {:>8} {:>8} {:>8} {:>11} {:>11} {:>11}",
        "case", "changes", "model", "+sizes", "paper", "err med mm", "err max mm", "paper med"
    );
    for (name, generate) in CASES {
        for changes in [2, 3, 4, 6, 10] {
            let r = rates(generate, changes, cfg, false);
            let rs = rates(generate, changes, cfg, true);
            println!(
                "{name:<24} {changes:>7} {:>8.2} {:>8.2} {:>8.2} {:>11.2} {:>11.2} {:>11.2}",
                r.model,
                rs.model,
                r.paper,
                1e3 * r.model_err_median_m,
                1e3 * r.model_err_max_m,
                1e3 * r.paper_err_median_m,
            );
            // Small bends need more changes: the anchor is withheld until its sigma is 4 mm.
            let floor = match (name, changes) {
                (_, 2) if name.starts_with("hinged") => 0.0,
                ("hinged", 3) => 0.3,
                ("hinged", 4) => 0.6,
                ("hinged", 6) => 0.9,
                ("hinged, large bends", 3) => 0.9,
                _ => 0.95,
            };
            assert!(
                r.model.min(rs.model) >= floor,
                "{name}, {changes} changes: model comparison right in {} ({} with sizes)",
                r.model,
                rs.model
            );
        }
    }
}

#[test]
fn hinge_found_with_anchor_within_a_centimetre_after_four_changes() {
    let mut rng = Rng(7);
    let run = hinged(&mut rng, 4);
    let det = detect(&run.observed(&mut rng), HingeConfig::default());
    let hinges = det.hinges();
    assert_eq!(hinges.len(), 1, "{:?}", det.pair_model(0, 1));
    let h = hinges[0];
    assert_eq!(h.boxes, [0, 1]);
    let [c_a, c_b] = run.hinge.unwrap();
    let w = run.anchor_world().unwrap();
    assert!(dist(h.anchor, w) < 0.01, "{h:?} vs {w:?}");
    assert!(dist(h.anchor_in_boxes[0], c_a) < 0.01);
    assert!(dist(h.anchor_in_boxes[1], c_b) < 0.01);
    assert!(h.confidence > 0.5 && h.confidence <= 1.0);
    let m = det.pair_model(0, 1).unwrap();
    assert_eq!(m.best, JointModel::Revolute);
    assert!(m.anchor_sigma_m <= HingeConfig::default().max_anchor_sigma_m);
    // The hinge matrix holds the anchor in the row box's axes, NaN elsewhere.
    let mat = det.hinge_matrix();
    assert_eq!(mat.get(0, 1), Some(h.anchor_in_boxes[0]));
    assert_eq!(mat.get(1, 0), Some(h.anchor_in_boxes[1]));
    assert!(mat.x_m[0].is_nan() && mat.get(0, 0).is_none() && mat.get(0, 2).is_none());
}

/// Noise-free: both rules recover the anchor exactly, in both orders.
#[test]
fn exact_motion_gives_the_exact_anchor_under_both_rules() {
    let mut rng = Rng(11);
    let run = hinged(&mut rng, 4);
    let obs: Vec<Configuration> = run
        .truth
        .iter()
        .enumerate()
        .map(|(k, ps)| Configuration {
            stamp_ns: k as u64,
            poses: ps.iter().copied().map(Some).collect(),
        })
        .collect();
    let det = detect(&obs, HingeConfig::default());
    let [c_a, c_b] = run.hinge.unwrap();
    let h = det.hinges()[0];
    assert!(dist(h.anchor_in_boxes[0], c_a) < 1e-9);
    assert!(dist(h.anchor_in_boxes[1], c_b) < 1e-9);
    assert!(dist(h.anchor, run.anchor_world().unwrap()) < 1e-9);
    let p01 = det.paper_joint(0, 1).unwrap();
    let p10 = det.paper_joint(1, 0).unwrap();
    assert!(p01.joint && p10.joint);
    assert_eq!(p01.centres, 4);
    assert!(dist(p01.mean_m, c_a) < 1e-9 && dist(p10.mean_m, c_b) < 1e-9);
    assert!(p01.variance_m2 < 1e-18);
    let pm = det.paper_matrix();
    assert!(dist(pm.get(0, 1).unwrap(), c_a) < 1e-9);
    assert!(dist(pm.get(1, 0).unwrap(), c_b) < 1e-9);
}

/// Swapping the boxes' ids gives the same world anchor, and (a, b) and (b, a) agree.
#[test]
fn both_orders_agree_on_the_world_point() {
    let mut rng = Rng(23);
    let run = hinged(&mut rng, 4);
    let obs = run.observed(&mut rng);
    let swapped: Vec<Configuration> = obs
        .iter()
        .map(|c| Configuration {
            stamp_ns: c.stamp_ns,
            poses: vec![c.poses[1], c.poses[0]],
        })
        .collect();
    let d1 = detect(&obs, HingeConfig::default());
    let d2 = detect(&swapped, HingeConfig::default());
    let (h1, h2) = (d1.hinges()[0], d2.hinges()[0]);
    assert!(dist(h1.anchor, h2.anchor) < 1e-9);
    assert!(dist(h1.anchor_in_boxes[0], h2.anchor_in_boxes[1]) < 1e-9);
    assert!(dist(h1.anchor_in_boxes[1], h2.anchor_in_boxes[0]) < 1e-9);
    assert!((h1.confidence - h2.confidence).abs() < 1e-9);
    // In one detector, the ordered pairs carry the same point: map both into the world.
    let last = &obs.last().unwrap().poses;
    let (pa, pb) = (last[0].unwrap(), last[1].unwrap());
    let m01 = d1.pair_model(0, 1).unwrap().anchor_in_boxes.unwrap();
    let m10 = d1.pair_model(1, 0).unwrap().anchor_in_boxes.unwrap();
    assert_eq!(m01, [m10[1], m10[0]]);
    let gap = dist(pa.transform_point(m01[0]), pb.transform_point(m10[0]));
    assert!(gap < 0.005, "the two boxes' anchors are {gap} m apart");
}

/// A single relative rotation, then many still frames: the revolute model fits (two relative
/// poses are always a rotation about some point), but the spread test refuses it, under both rules
/// (the paper's rule with all pairs of frames would otherwise get the same centre many times).
#[test]
fn one_relative_rotation_is_not_a_hinge() {
    for all_frame_pairs in [false, true] {
        let mut rng = Rng(5);
        let mut ps = neighbours(&mut rng);
        let mut truth = vec![ps];
        ps[1] = push_alone(ps[1], &mut rng, 0.05, 0.0, 0.0);
        for _ in 0..8 {
            truth.push(ps);
        }
        let run = Run { truth, hinge: None };
        let cfg = HingeConfig {
            all_frame_pairs,
            ..HingeConfig::default()
        };
        let det = detect(&run.observed(&mut rng), cfg);
        let m = det.pair_model(0, 1).unwrap();
        assert!(m.distinct_angles <= 2, "{m:?}");
        assert!(!m.hinge && det.hinges().is_empty());
        assert!(!det.paper_joint(0, 1).unwrap().joint);
    }
}

/// The glued pair is called rigid, and both rules find no hinge; so is a pair that never moves.
#[test]
fn glued_pair_is_rigid() {
    let mut rng = Rng(3);
    let run = glued(&mut rng, 6);
    let det = detect(&run.observed(&mut rng), HingeConfig::default());
    let m = det.pair_model(0, 1).unwrap();
    assert_eq!(m.best, JointModel::Rigid, "{m:?}");
    assert!(det.hinges().is_empty());
    assert!(!det.paper_joint(0, 1).unwrap().joint);
    assert!(det.hinge_matrix().x_m.iter().all(|x| x.is_nan()));

    let still = Run {
        truth: vec![run.truth[0]; 6],
        hinge: None,
    };
    let det = detect(&still.observed(&mut rng), HingeConfig::default());
    assert_eq!(det.pair_model(0, 1).unwrap().best, JointModel::Rigid);
    assert!(det.hinges().is_empty());
}

/// Unseen boxes, NaN and infinite poses are skipped and counted; nothing NaN comes out, and the
/// hinge is found from the frames where both boxes were seen.
#[test]
fn missing_and_nan_observations() {
    let mut rng = Rng(41);
    let run = hinged(&mut rng, 12);
    let mut obs = run.observed(&mut rng);
    obs[1].poses[1] = None;
    obs[2].poses[0] = Some(PlanarPose::new(f64::NAN, 0.0, 0.0));
    obs[4].poses[1] = Some(PlanarPose::new(0.3, 0.1, f64::INFINITY));
    obs[5].poses = vec![obs[5].poses[0]];
    let det = detect(&obs, HingeConfig::default());
    assert_eq!(det.skipped_non_finite(), 2);
    assert_eq!(det.frames(), 13);
    let m = det.pair_model(0, 1).unwrap();
    assert_eq!(m.frames, 9);
    assert!(m.bic.iter().all(|b| !b.is_nan()) && m.posterior.iter().all(|p| p.is_finite()));
    let h = det.hinges();
    assert_eq!(h.len(), 1, "{m:?}");
    assert!(dist(h[0].anchor, run.anchor_world().unwrap()) < 0.01);
    assert!(h[0].anchor.iter().all(|x| x.is_finite()));

    // Every pose NaN: nothing at all, and no panic.
    let nan = PlanarPose::new(f64::NAN, f64::NAN, f64::NAN);
    let mut det = HingeDetector::new(2, HingeConfig::default());
    for k in 0..5 {
        let r = det.update(k, &[Some(nan), Some(nan), Some(nan)]);
        assert_eq!((r.non_finite, r.extra, r.seen), (2, 1, 0));
    }
    assert!(det.pair_model(0, 1).is_none() && det.hinges().is_empty());
    assert!(det.paper_joint(0, 1).unwrap().mean_m[0].is_nan());
    // A stale stamp is skipped.
    assert!(!det.update(2, &[None, None]).accepted);
    assert_eq!(det.skipped_stale(), 1);
    // Out-of-range and diagonal queries.
    assert!(det.pair_model(0, 0).is_none() && det.pair_model(0, 9).is_none());
    assert!(
        HingeDetector::new(0, HingeConfig::default())
            .hinges()
            .is_empty()
    );
}

/// Three boxes: a hinge between 0 and 2, box 1 pushed alone beside them.
#[test]
fn three_boxes_one_hinge() {
    let mut rng = Rng(99);
    let run = hinged(&mut rng, 6);
    let free = free_static_and_rotating(&mut rng, 6);
    let mut det = HingeDetector::new(3, HingeConfig::default());
    for (k, (h, f)) in run.truth.iter().zip(&free.truth).enumerate() {
        let poses = [h[0], f[1], h[1]].map(|p| Some(noisy(p, &mut rng)));
        det.update(k as u64, &poses);
    }
    let hinges = det.hinges();
    assert_eq!(hinges.len(), 1, "{:?}", det.pair_models());
    assert_eq!(hinges[0].boxes, [0, 2]);
    let mat = det.hinge_matrix();
    assert!(mat.get(0, 2).is_some() && mat.get(2, 0).is_some());
    assert!(mat.get(0, 1).is_none() && mat.get(1, 2).is_none());
}

/// The detected list serialises with the scenario format's field names.
#[test]
fn json_field_names() {
    let mut rng = Rng(7);
    let run = hinged(&mut rng, 4);
    let det = detect(&run.observed(&mut rng), HingeConfig::default());
    let v = serde_json::to_value(det.hinges()).unwrap();
    let h = &v[0];
    assert_eq!(h["boxes"], serde_json::json!([0, 1]));
    assert!(h["anchor"].as_array().unwrap().len() == 2);
    assert!(h["anchor_in_boxes"][1].as_array().unwrap().len() == 2);
    let c = h["confidence"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&c));
    assert_eq!(h.as_object().unwrap().len(), 4);
}

/// The paper's rule on noisy data, beside the model comparison: it needs larger rotations for
/// its centres (each centre's error grows as 1 / rotation), so it is reported, with a floor.
#[test]
fn paper_rule_on_noisy_data() {
    let cfg = HingeConfig::default();
    let hinge = rates(hinged, 6, cfg, false);
    let glue = rates(glued, 6, cfg, false);
    let free = rates(free_static_and_rotating, 6, cfg, false);
    println!(
        "paper rule, 6 changes: hinged {} glued {} static+rotating {}",
        hinge.paper, glue.paper, free.paper
    );
    assert!(glue.paper >= 0.95);
    assert!(hinge.paper >= 0.5);
}

/// The cost of one update and of the queries (printed with `--nocapture`; not a benchmark).
#[test]
fn cost_per_update() {
    for n in [2usize, 5, 10] {
        let mut rng = Rng(1);
        let frames = 2000;
        let obs: Vec<Vec<Option<PlanarPose>>> = (0..frames)
            .map(|_| {
                (0..n)
                    .map(|_| Some(noisy(start_a(&mut rng), &mut rng)))
                    .collect()
            })
            .collect();
        let mut det = HingeDetector::new(n, HingeConfig::default());
        let t = std::time::Instant::now();
        for (k, o) in obs.iter().enumerate() {
            det.update(k as u64, o);
        }
        let per_update = t.elapsed().as_secs_f64() / frames as f64;
        let t = std::time::Instant::now();
        let h = det.hinges();
        let query = t.elapsed().as_secs_f64();
        println!(
            "n = {n:>2}: update {:.2} us ({} pairs), hinges() {:.2} us, {} hinges",
            1e6 * per_update,
            n * (n - 1) / 2,
            1e6 * query,
            h.len()
        );
    }
}

/// The paper's rule with a centre from every pair of frames: the same joint on exact data, more
/// centres, and no joint for a pushed-alone box.
#[test]
fn paper_rule_over_all_frame_pairs() {
    let cfg = HingeConfig {
        all_frame_pairs: true,
        ..HingeConfig::default()
    };
    let mut rng = Rng(11);
    let run = hinged(&mut rng, 4);
    let exact: Vec<Configuration> = run
        .truth
        .iter()
        .enumerate()
        .map(|(k, ps)| Configuration {
            stamp_ns: k as u64,
            poses: ps.iter().copied().map(Some).collect(),
        })
        .collect();
    let det = detect(&exact, cfg);
    let p = det.paper_joint(0, 1).unwrap();
    assert!(p.joint && p.centres + p.small_rotations == 10);
    assert!(dist(p.mean_m, run.hinge.unwrap()[0]) < 1e-9);
    let free = free_static_and_rotating(&mut rng, 6);
    let det = detect(&free.observed(&mut rng), cfg);
    assert!(!det.paper_joint(0, 1).unwrap().joint);
    assert!(det.hinges().is_empty());
}
