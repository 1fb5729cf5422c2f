//! Survey of the push-motion learners on boxes whose physics they were not written against:
//! `friction` ([`LearnedFriction`]), `rls` ([`LearnedViscous`] with the RLS estimator) and
//! `paper` (the paper's law), each predicting every push of a box from the pushes before it.
//!
//! ```text
//! cargo run -p slp-planner --release --example friction_survey [-- --boxes N --seed S
//!     --mujoco DIR ...]
//! ```
//!
//! Synthetic truth: the planner's Coulomb references (`LoadShifted` on corner, grid, ring and
//! random supports, a load-shifted grid about an off-centre centre of mass, `CoulombPatch` with
//! random loads), pusher friction 0.1-0.5, push heights 0.3-0.6 of the box's height, camera
//! noise 0.5 mm / 0.3 degree on every observed pose. The learners see only the observed poses,
//! the box's footprint and the pusher's path and radius.
//!
//! MuJoCo logs (`--mujoco DIR`, repeatable): the push-log JSONL of `docs/push-log.md` in
//! `DIR/boxes.jsonl`; `DIR/truth.json`, when present, only names each box's support kind for
//! the tables. The log is read by `slp_planner::push_log` (as `slp learn --from` reads it) and
//! resampled here on the survey's own 10 ms clock.

use std::collections::BTreeMap;
use std::time::Instant;

use slp_hal::PlanarPose;
use slp_planner::{
    BoxSize, ContactSolution, CoulombPatch, Edge, EstimatorKind, LearnedFriction, LearnedViscous,
    LoadShifted, MotionModel, Noise, Observation, OffsetCentre, PlannerError, Push, PusherMotion,
    PusherTrack, QuasiStatic, SupportPoint, simulate_pusher_path,
};

/// The survey's draws: the project's seeded stream, with a normal deviate.
struct Rng(slp_hal::math::SplitMix64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0.next_u64()
    }
    fn uniform(&mut self, a: f64, b: f64) -> f64 {
        self.0.range(a, b)
    }
    fn normal(&mut self) -> f64 {
        let u = self.uniform(1e-12, 1.0);
        let v = self.uniform(0.0, 1.0);
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
}

enum Truth {
    Shifted(LoadShifted),
    OffCentre(OffsetCentre<LoadShifted>),
    Patch(CoulombPatch),
}

impl QuasiStatic for Truth {
    fn solve_contact(
        &self,
        contact: &slp_planner::Contact,
    ) -> Result<ContactSolution, PlannerError> {
        match self {
            Self::Shifted(l) => l.solve_contact(contact),
            Self::OffCentre(l) => l.solve_contact(contact),
            Self::Patch(l) => l.solve_contact(contact),
        }
    }
}

const KINDS: [&str; 6] = [
    "corners",
    "grid",
    "ring",
    "random",
    "random-loads",
    "off-centre",
];

/// One push as a learner sees it.
struct Seen {
    start: PlanarPose,
    end: PlanarPose,
    path: Vec<[f64; 2]>,
    dt_s: f64,
    radius_m: f64,
    /// The ideal model's prediction from the observed start (synthetic only).
    floor_end: Option<PlanarPose>,
}

struct BoxLog {
    kind: String,
    /// The hidden physics, for the verbose listing only.
    truth: String,
    size: BoxSize,
    pushes: Vec<Seen>,
}

fn synthetic_box(rng: &mut Rng, kind: &str, pushes: usize) -> Result<BoxLog, PlannerError> {
    let size = BoxSize::new(rng.uniform(0.05, 0.13), rng.uniform(0.05, 0.13));
    let height = rng.uniform(0.03, 0.07);
    let mu = rng.uniform(0.15, 0.8);
    let mu_p = rng.uniform(0.1, 0.5);
    let radius = rng.uniform(0.008, 0.02);
    let z_p = rng.uniform(0.3, 0.6) * height;
    let weight = 9.81 * rng.uniform(0.2, 1.0);
    let truth = synthetic_truth(rng, kind, size, mu, weight, z_p)?;
    let out = synthetic_pushes(rng, &truth, size, radius, mu_p, pushes);
    Ok(BoxLog {
        kind: kind.to_string(),
        truth: format!(
            "{:.0}x{:.0} mm mu {mu:.2} mu_p {mu_p:.2} z_p {:.0} mm (mu z_p {:.1} mm)",
            1e3 * size.length_m,
            1e3 * size.width_m,
            1e3 * z_p,
            1e3 * mu * z_p
        ),
        size,
        pushes: out,
    })
}

/// The hidden physics of a synthetic box of `kind` (supports drawn from `rng`).
fn synthetic_truth(
    rng: &mut Rng,
    kind: &str,
    size: BoxSize,
    mu: f64,
    weight: f64,
    z_p: f64,
) -> Result<Truth, PlannerError> {
    let (hx, hy) = (0.5 * size.length_m, 0.5 * size.width_m);
    let grid = |n: usize, d: [f64; 2]| -> Vec<[f64; 2]> {
        let mut v = Vec::new();
        for i in 0..n {
            for j in 0..n {
                v.push([
                    size.length_m * ((i as f64 + 0.5) / n as f64 - 0.5) - d[0],
                    size.width_m * ((j as f64 + 0.5) / n as f64 - 0.5) - d[1],
                ]);
            }
        }
        v
    };
    Ok(match kind {
        "corners" => {
            let k = rng.uniform(0.85, 0.98);
            let pts: Vec<[f64; 2]> = [[-1.0, -1.0], [-1.0, 1.0], [1.0, -1.0], [1.0, 1.0]]
                .iter()
                .map(|s| [s[0] * k * hx, s[1] * k * hy])
                .collect();
            Truth::Shifted(LoadShifted::from_points(&pts, mu, weight, z_p)?)
        }
        "grid" => {
            let n = 3 + (rng.next_u64() % 3) as usize;
            Truth::Shifted(LoadShifted::from_points(
                &grid(n, [0.0, 0.0]),
                mu,
                weight,
                z_p,
            )?)
        }
        "ring" => {
            let n = 8 + (rng.next_u64() % 5) as usize;
            let k = rng.uniform(0.7, 0.92);
            let pts: Vec<[f64; 2]> = (0..n)
                .map(|i| {
                    let a = std::f64::consts::TAU * i as f64 / n as f64;
                    [k * hx * a.cos(), k * hy * a.sin()]
                })
                .collect();
            Truth::Shifted(LoadShifted::from_points(&pts, mu, weight, z_p)?)
        }
        "random" => {
            let n = 6 + (rng.next_u64() % 7) as usize;
            let pts: Vec<[f64; 2]> = (0..n)
                .map(|_| [rng.uniform(-0.95, 0.95) * hx, rng.uniform(-0.95, 0.95) * hy])
                .collect();
            Truth::Shifted(LoadShifted::from_points(&pts, mu, weight, z_p)?)
        }
        "random-loads" => {
            let n = 6 + (rng.next_u64() % 7) as usize;
            let pts: Vec<SupportPoint> = (0..n)
                .map(|_| SupportPoint {
                    x_m: rng.uniform(-0.95, 0.95) * hx,
                    y_m: rng.uniform(-0.95, 0.95) * hy,
                    weight: rng.uniform(0.2, 1.0),
                })
                .collect();
            Truth::Patch(CoulombPatch::from_points(&pts, mu, weight)?)
        }
        _ => {
            let d = [rng.uniform(-0.25, 0.25) * hx, rng.uniform(-0.25, 0.25) * hy];
            Truth::OffCentre(OffsetCentre {
                inner: LoadShifted::from_points(&grid(4, d), mu, weight, z_p)?,
                d_m: d,
            })
        }
    })
}

/// Up to `pushes` pushes of a box whose physics is `truth`, as the camera sees them: random
/// faces, offsets, directions and travels, the box put back in the middle after each.
fn synthetic_pushes(
    rng: &mut Rng,
    truth: &Truth,
    size: BoxSize,
    radius: f64,
    mu_p: f64,
    pushes: usize,
) -> Vec<Seen> {
    let noise = |rng: &mut Rng, p: PlanarPose| {
        PlanarPose::new(
            p.x_m + 0.0005 * rng.normal(),
            p.y_m + 0.0005 * rng.normal(),
            p.theta_rad + 0.3f64.to_radians() * rng.normal(),
        )
    };
    let mut pose = PlanarPose::new(0.4, 0.0, rng.uniform(-3.0, 3.0));
    let mut seen_start = noise(rng, pose);
    let mut out = Vec::new();
    let mut tries = 0;
    while out.len() < pushes && tries < 40 * pushes {
        tries += 1;
        let edge = Edge::ALL[(rng.next_u64() % 4) as usize];
        let (h, half) = edge.half_extents(size);
        let u = rng.uniform(-0.45, 0.45) * half;
        let angle = rng.uniform(-25.0, 25.0).to_radians();
        let travel = rng.uniform(0.03, 0.08);
        let n = edge.inward_normal();
        let t = edge.tangent();
        let dir = [
            angle.cos() * n[0] + angle.sin() * t[0],
            angle.cos() * n[1] + angle.sin() * t[1],
        ];
        let gap = 0.005;
        // Pusher centre in body axes, `gap` before touching the face at offset `u`.
        let q0 = [
            -h * n[0] + u * t[0] - (radius + gap) * n[0],
            -h * n[1] + u * t[1] - (radius + gap) * n[1],
        ];
        let speed = 0.02;
        let dt = 0.02;
        let steps = ((travel + gap) / (speed * dt)).ceil() as usize;
        let path: Vec<[f64; 2]> = (0..=steps)
            .map(|k| {
                let s = speed * dt * k as f64;
                pose.transform_point([q0[0] + s * dir[0], q0[1] + s * dir[1]])
            })
            .collect();
        let Ok(end) = simulate_pusher_path(truth, pose, size, edge, &path, dt, radius, mu_p) else {
            continue; // tipped or jammed: another push
        };
        if (end.pose.x_m - pose.x_m).hypot(end.pose.y_m - pose.y_m) < 0.005 {
            continue;
        }
        let seen_end = noise(rng, end.pose);
        let floor_end =
            simulate_pusher_path(truth, seen_start, size, edge, &path, dt, radius, mu_p)
                .ok()
                .map(|o| o.pose);
        out.push(Seen {
            start: seen_start,
            end: seen_end,
            path,
            dt_s: dt,
            radius_m: radius,
            floor_end,
        });
        // Back to the middle of the table, as a person would put it (the pose is the box's).
        pose = PlanarPose::new(0.4, 0.0, end.pose.theta_rad);
        seen_start = noise(rng, pose);
    }
    out
}

/// The push primitive a learner is told: the face the pusher first meets in the observed start's
/// body frame, its offset there, the mean velocity after contact, the time in contact.
fn primitive(size: BoxSize, s: &Seen, mu_p_assumed: f64) -> Option<(Push, PusherTrack)> {
    let (hx, hy) = (0.5 * size.length_m, 0.5 * size.width_m);
    let r = s.radius_m;
    let body: Vec<[f64; 2]> = s
        .path
        .iter()
        .map(|q| s.start.inverse_transform_point(*q))
        .collect();
    // The first sample whose disc reaches the footprint (grown by 1 mm).
    let inside = |q: [f64; 2]| {
        let ex = (q[0].abs() - hx).max(0.0);
        let ey = (q[1].abs() - hy).max(0.0);
        ex.hypot(ey) <= r + 0.001
    };
    let i0 = body.iter().position(|q| inside(*q))?;
    let q = body[i0];
    let (ex, ey) = (q[0].abs() - hx, q[1].abs() - hy);
    let edge = if ex > ey {
        if q[0] > 0.0 { Edge::PosX } else { Edge::NegX }
    } else if q[1] > 0.0 {
        Edge::PosY
    } else {
        Edge::NegY
    };
    let (_, half) = edge.half_extents(size);
    let t = edge.tangent();
    let offset = (q[0] * t[0] + q[1] * t[1]).clamp(-0.98 * half, 0.98 * half);
    let last = s.path.len() - 1;
    if last <= i0 {
        return None;
    }
    let duration = (last - i0) as f64 * s.dt_s;
    let a = s.path[i0];
    let b = s.path[last];
    let mut v = [(b[0] - a[0]) / duration, (b[1] - a[1]) / duration];
    let nw =
        slp_hal::PlanarPose::new(0.0, 0.0, s.start.theta_rad).transform_point(edge.inward_normal());
    let vn = v[0] * nw[0] + v[1] * nw[1];
    if vn <= 1e-6 {
        let sp = v[0].hypot(v[1]).max(1e-3);
        v = [sp * nw[0], sp * nw[1]];
    }
    let push = Push {
        start: s.start,
        size,
        edge,
        offset_m: offset,
        motion: PusherMotion::WorldStraight {
            velocity_m_s: v,
            mu_pusher: mu_p_assumed,
        },
        duration_s: duration,
        pusher_radius_m: r,
    };
    let track = PusherTrack {
        points_m: s.path.clone(),
        dt_s: s.dt_s,
        mu_pusher: mu_p_assumed,
        radius_m: r,
    };
    Some((push, track))
}

fn errors(p: PlanarPose, o: PlanarPose) -> (f64, f64) {
    let d = slp_hal::math::wrap_angle(p.theta_rad - o.theta_rad);
    (
        1e3 * (p.x_m - o.x_m).hypot(p.y_m - o.y_m),
        d.abs().to_degrees(),
    )
}

/// The caller's assumption about the pusher's friction (the learners that do not learn it use
/// it; `friction` ignores it).
const MU_P_ASSUMED: f64 = 0.2;

#[derive(Default)]
struct Tally {
    mm: Vec<f64>,
    deg: Vec<f64>,
}

impl Tally {
    fn add(&mut self, e: (f64, f64)) {
        self.mm.push(e.0);
        self.deg.push(e.1);
    }
}

/// The nearest-rank quantile of `v` (the stack's one percentile); NaN for no samples.
fn quantile(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    slp_hal::math::percentile(&s, q)
}

struct Survey {
    /// (estimator, kind) -> errors from the third push on.
    tallies: BTreeMap<(String, String), Tally>,
    update_s: Vec<(usize, f64)>,
    failures: BTreeMap<String, usize>,
    params: Vec<String>,
}

fn run(logs: &[BoxLog], verbose: bool) -> Survey {
    let mut sv = Survey {
        tallies: BTreeMap::new(),
        update_s: Vec::new(),
        failures: BTreeMap::new(),
        params: Vec::new(),
    };
    let noise = Noise {
        position_m: 0.0005 * std::f64::consts::SQRT_2,
        angle_rad: 0.3f64.to_radians() * std::f64::consts::SQRT_2,
        ..Noise::default()
    };
    for (b, log) in logs.iter().enumerate() {
        let Ok(mut fr) = LearnedFriction::for_box(log.size, 0.5, noise) else {
            continue;
        };
        let mut models: Vec<(&str, LearnedViscous)> =
            [("rls", EstimatorKind::Rls), ("paper", EstimatorKind::Paper)]
                .into_iter()
                .filter_map(|(n, k)| {
                    LearnedViscous::for_box(k, log.size.length_m, log.size.width_m, 0.5)
                        .ok()
                        .map(|m| (n, m))
                })
                .collect();
        for (k, s) in log.pushes.iter().enumerate() {
            let Some((push, track)) = primitive(log.size, s, MU_P_ASSUMED) else {
                *sv.failures.entry("no contact".into()).or_default() += 1;
                continue;
            };
            let counted = k >= 2;
            let tally = |sv: &mut Survey, name: &str, e: (f64, f64)| {
                if counted {
                    let stage = if k < 4 { "pushes 3-4" } else { "pushes 5+" };
                    for kind in [log.kind.as_str(), "all", stage] {
                        sv.tallies
                            .entry((name.to_string(), kind.to_string()))
                            .or_default()
                            .add(e);
                    }
                }
            };
            if let Some(f) = s.floor_end {
                tally(&mut sv, "floor", errors(f, s.end));
            }
            let obs = Observation {
                pose: s.end,
                mean_force_n: None,
            };
            match fr.predict_along(&push, &track) {
                Ok(p) => {
                    let e = errors(p.outcome.pose, s.end);
                    if verbose {
                        println!(
                            "  push {k} {:?} u {:+.2} moved {:.0} mm turned {:.0} deg: friction {:.1} mm {:.1} deg",
                            push.edge,
                            push.offset_m / push.edge.half_extents(push.size).1,
                            1e3 * (s.end.x_m - s.start.x_m).hypot(s.end.y_m - s.start.y_m),
                            (s.end.theta_rad - s.start.theta_rad).to_degrees(),
                            e.0,
                            e.1
                        );
                    }
                    tally(&mut sv, "friction", e)
                }
                Err(_) => *sv.failures.entry("friction predict".into()).or_default() += 1,
            }
            let t0 = Instant::now();
            if fr.update_along(&push, &track, &obs).is_err() {
                *sv.failures.entry("friction update".into()).or_default() += 1;
            }
            sv.update_s.push((fr.pushes(), t0.elapsed().as_secs_f64()));
            for (name, m) in &mut models {
                match m.predict_along(&push, &track) {
                    Ok(p) => tally(&mut sv, name, errors(p.outcome.pose, s.end)),
                    Err(_) => *sv.failures.entry(format!("{name} predict")).or_default() += 1,
                }
                // The paper's law needs the normal primitive.
                let learn = if *name == "paper" {
                    let PusherMotion::WorldStraight { velocity_m_s, .. } = push.motion else {
                        unreachable!()
                    };
                    let nw = PlanarPose::new(0.0, 0.0, push.start.theta_rad)
                        .transform_point(push.edge.inward_normal());
                    Push {
                        motion: PusherMotion::BodyNormal {
                            speed_m_s: velocity_m_s[0] * nw[0] + velocity_m_s[1] * nw[1],
                        },
                        ..push
                    }
                } else {
                    push
                };
                if m.update(&learn, &obs).is_err() {
                    *sv.failures.entry(format!("{name} update")).or_default() += 1;
                }
            }
        }
        if verbose {
            // In-sample: every push of the box again with the final fit.
            let mut worst = (0.0f64, 0.0f64);
            for s in &log.pushes {
                if let Some((push, track)) = primitive(log.size, s, MU_P_ASSUMED)
                    && let Ok(p) = fr.predict_along(&push, &track)
                {
                    let e = errors(p.outcome.pose, s.end);
                    worst = (worst.0.max(e.0), worst.1.max(e.1));
                }
            }
            println!(
                "  in-sample worst {:.1} mm {:.1} deg, chi2 {:.1}",
                worst.0,
                worst.1,
                fr.chi2()
            );
        }
        if let Ok(p) = fr.parameters() {
            let line = format!(
                "box {b:2} {:12} c {:5.1}+-{:4.1} mm  mu_p {:.2}+-{:.2}  L {:5.1}+-{:4.1} mm  p {:.2}+-{:.2}  a {:+.2}+-{:.2}  offset {}  lnB {:6.1}",
                log.kind,
                1e3 * p.c_m.0,
                1e3 * p.c_m.1,
                p.mu_pusher.0,
                p.mu_pusher.1,
                1e3 * p.shift_m.0,
                1e3 * p.shift_m.1,
                p.shape_p.0,
                p.shape_p.1,
                p.anisotropy.0,
                p.anisotropy.1,
                p.offset_m.map_or("-".to_string(), |(o, s)| format!(
                    "({:.1}+-{:.1}, {:.1}+-{:.1}) mm",
                    1e3 * o[0],
                    1e3 * s[0],
                    1e3 * o[1],
                    1e3 * s[1]
                )),
                p.offset_log_bayes,
            );
            if verbose {
                println!("{line}\n    truth {}", log.truth);
            }
            sv.params.push(line);
        }
    }
    sv
}

fn print(title: &str, sv: &Survey, kinds: &[String]) {
    println!("\n### {title}\n");
    println!("Errors from each box's third push on: median / p90, mm and degrees.\n");
    let names = ["friction", "rls", "paper", "floor"];
    print!("| kind | n |");
    for n in names {
        print!(" {n} |");
    }
    println!();
    print!("| --- | --- |");
    for _ in names {
        print!(" --- |");
    }
    println!();
    let mut all = kinds.to_vec();
    all.push("all".into());
    all.push("pushes 3-4".into());
    all.push("pushes 5+".into());
    for kind in &all {
        let n = sv
            .tallies
            .get(&("friction".to_string(), kind.clone()))
            .map_or(0, |t| t.mm.len());
        print!("| {kind} | {n} |");
        for name in names {
            match sv.tallies.get(&(name.to_string(), kind.clone())) {
                Some(t) => print!(
                    " {:.1} / {:.1} mm, {:.1} / {:.1} deg |",
                    quantile(&t.mm, 0.5),
                    quantile(&t.mm, 0.9),
                    quantile(&t.deg, 0.5),
                    quantile(&t.deg, 0.9)
                ),
                None => print!(" - |"),
            }
        }
        println!();
    }
    if !sv.failures.is_empty() {
        println!("\nfailures: {:?}", sv.failures);
    }
    let mut by_n: BTreeMap<usize, Vec<f64>> = BTreeMap::new();
    for (n, t) in &sv.update_s {
        by_n.entry(*n).or_default().push(*t);
    }
    print!("\nfriction update time (median ms by pushes learned):");
    for (n, v) in by_n {
        print!(" {n}: {:.1}", 1e3 * quantile(&v, 0.5));
    }
    println!();
}

/// The boxes of `DIR/boxes.jsonl`, each push's path resampled every 10 ms, with the support
/// kinds `DIR/truth.json` names.
fn read_mujoco(dir: &str) -> Result<Vec<BoxLog>, String> {
    let text = std::fs::read_to_string(format!("{dir}/boxes.jsonl"))
        .map_err(|e| format!("{dir}/boxes.jsonl: {e}"))?;
    let kinds: BTreeMap<i64, String> = std::fs::read_to_string(format!("{dir}/truth.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .and_then(|v| {
            v.get("boxes")?.as_array().map(|a| {
                a.iter()
                    .filter_map(|b| {
                        Some((
                            b.get("box")?.as_i64()?,
                            b.get("kind")?.as_str()?.to_string(),
                        ))
                    })
                    .collect()
            })
        })
        .unwrap_or_default();
    let pushes =
        slp_planner::push_log::parse(&text).map_err(|e| format!("{dir}/boxes.jsonl: {e}"))?;
    let mut boxes: BTreeMap<i64, BoxLog> = BTreeMap::new();
    for p in pushes {
        let id = i64::try_from(p.box_id)
            .map_err(|e| format!("{dir}/boxes.jsonl: box {}: {e}", p.box_id))?;
        let size = BoxSize::new(p.size.length_m, p.size.breadth_m);
        let radius = p.pusher.radius_m;
        let raw = &p.pusher.path;
        // Resampled at a uniform 10 ms (linear), as the track needs.
        let dt = 0.01;
        let t_end = raw[raw.len() - 1][0];
        let n = ((t_end - raw[0][0]) / dt).floor() as usize;
        let mut path = Vec::with_capacity(n + 1);
        let mut j = 0;
        for k in 0..=n {
            let t = raw[0][0] + k as f64 * dt;
            while j + 2 < raw.len() && raw[j + 1][0] < t {
                j += 1;
            }
            let (a, b) = (raw[j], raw[j + 1]);
            let f = if b[0] > a[0] {
                ((t - a[0]) / (b[0] - a[0])).clamp(0.0, 1.0)
            } else {
                0.0
            };
            path.push([a[1] + f * (b[1] - a[1]), a[2] + f * (b[2] - a[2])]);
        }
        let entry = boxes.entry(id).or_insert_with(|| BoxLog {
            kind: kinds.get(&id).cloned().unwrap_or_else(|| "mujoco".into()),
            truth: String::new(),
            size,
            pushes: Vec::new(),
        });
        entry.pushes.push(Seen {
            start: p.start.into(),
            end: p.end.into(),
            path,
            dt_s: dt,
            radius_m: radius,
            floor_end: None,
        });
    }
    Ok(boxes.into_values().collect())
}

/// Diagnosis only (`--diagnose DIR`): the planner's load-shifted Coulomb model with each
/// MuJoCo box's hidden truth (supports, friction, pusher height and friction, centre of mass)
/// along the logged pusher path, against the logged end: how far the engine is from that
/// physics. No learner sees any of this.
fn diagnose(dir: &str) -> Result<(), String> {
    let logs = read_mujoco(dir)?;
    let text = std::fs::read_to_string(format!("{dir}/truth.json")).map_err(|e| e.to_string())?;
    let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| e.to_string())?;
    let boxes = v
        .get("boxes")
        .and_then(serde_json::Value::as_array)
        .ok_or("no boxes")?;
    let mut tallies: BTreeMap<String, Tally> = BTreeMap::new();
    for (log, b) in logs.iter().zip(boxes) {
        let f = |k: &str| {
            b.get(k)
                .and_then(serde_json::Value::as_f64)
                .unwrap_or(f64::NAN)
        };
        let com: Vec<f64> = b
            .get("com_body_m")
            .and_then(serde_json::Value::as_array)
            .map(|a| a.iter().filter_map(serde_json::Value::as_f64).collect())
            .unwrap_or_default();
        let d = [
            com.first().copied().unwrap_or(0.0),
            com.get(1).copied().unwrap_or(0.0),
        ];
        let pts: Vec<[f64; 2]> = b
            .get("support_points_body_m")
            .and_then(serde_json::Value::as_array)
            .map(|a| {
                a.iter()
                    .filter_map(|p| {
                        let p = p.as_array()?;
                        Some([p[0].as_f64()? - d[0], p[1].as_f64()? - d[1]])
                    })
                    .collect()
            })
            .unwrap_or_default();
        let (mu, mu_p, z_p) = (f("mu_table"), f("mu_pusher"), f("pusher_height_m"));
        let Ok(inner) = LoadShifted::from_points(&pts, mu, 9.81 * f("mass_kg"), z_p) else {
            continue;
        };
        let law = OffsetCentre { inner, d_m: d };
        for (k, s) in log.pushes.iter().enumerate() {
            let Some((push, _)) = primitive(log.size, s, 0.0) else {
                continue;
            };
            for (name, mp) in [("truth mu_p", mu_p), ("mu_p 0", 0.0)] {
                let e = simulate_pusher_path(
                    &law, s.start, log.size, push.edge, &s.path, s.dt_s, s.radius_m, mp,
                )
                .map_or((f64::NAN, f64::NAN), |o| errors(o.pose, s.end));
                if name == "truth mu_p" {
                    println!(
                        "box {} {} push {k} {:?} u {:+.2}: load-shifted truth {:.1} mm {:.1} deg",
                        b.get("box")
                            .and_then(serde_json::Value::as_i64)
                            .unwrap_or(-1),
                        log.kind,
                        push.edge,
                        push.offset_m / push.edge.half_extents(push.size).1,
                        e.0,
                        e.1
                    );
                }
                tallies
                    .entry(format!("{} {name}", log.kind))
                    .or_default()
                    .add(e);
            }
        }
    }
    for (k, t) in &tallies {
        println!(
            "{k}: median {:.1} mm {:.1} deg, p90 {:.1} mm {:.1} deg",
            quantile(&t.mm, 0.5),
            quantile(&t.deg, 0.5),
            quantile(&t.mm, 0.9),
            quantile(&t.deg, 0.9)
        );
    }
    Ok(())
}

fn main() {
    let mut args = std::env::args().skip(1);
    let mut boxes_per_kind = 5;
    let mut seed = 1;
    let mut pushes = 8;
    let mut mujoco = Vec::new();
    let mut synthetic = true;
    let mut verbose = false;
    while let Some(a) = args.next() {
        match a.as_str() {
            "--boxes" => boxes_per_kind = args.next().and_then(|v| v.parse().ok()).unwrap_or(5),
            "--seed" => seed = args.next().and_then(|v| v.parse().ok()).unwrap_or(1),
            "--pushes" => pushes = args.next().and_then(|v| v.parse().ok()).unwrap_or(8),
            "--mujoco" => mujoco.extend(args.next()),
            "--no-synthetic" => synthetic = false,
            "--verbose" => verbose = true,
            "--diagnose" => {
                if let Some(d) = args.next()
                    && let Err(e) = diagnose(&d)
                {
                    eprintln!("{e}");
                }
                return;
            }
            other => {
                eprintln!("unknown argument {other}");
                std::process::exit(2);
            }
        }
    }
    if synthetic {
        let mut rng = Rng(slp_hal::math::SplitMix64::new(seed));
        let mut logs = Vec::new();
        for _ in 0..boxes_per_kind {
            for kind in KINDS {
                match synthetic_box(&mut rng, kind, pushes) {
                    Ok(b) => logs.push(b),
                    Err(e) => eprintln!("{kind}: {e}"),
                }
            }
        }
        let sv = run(&logs, verbose);
        let kinds: Vec<String> = KINDS.iter().map(|k| (*k).to_string()).collect();
        print(
            &format!(
                "Synthetic Coulomb boxes (seed {seed}, {} boxes, {pushes} pushes each)",
                logs.len()
            ),
            &sv,
            &kinds,
        );
    }
    for dir in mujoco {
        match read_mujoco(&dir) {
            Ok(logs) => {
                let mut kinds: Vec<String> = logs.iter().map(|b| b.kind.clone()).collect();
                kinds.sort();
                kinds.dedup();
                let sv = run(&logs, verbose);
                print(
                    &format!("MuJoCo logs {dir} ({} boxes)", logs.len()),
                    &sv,
                    &kinds,
                );
            }
            Err(e) => eprintln!("{e}"),
        }
    }
}
