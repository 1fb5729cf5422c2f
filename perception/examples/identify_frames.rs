//! Side-by-side benchmark of box identification, slp's half: renders generated scenes with the
//! simulator's camera, writes them as PNG files with the truth, then times slp's pipeline on the
//! files and scores it against the truth. `scripts/opencv-identify-bench.py` runs the paper's
//! pipeline in OpenCV on the same files and prints the same table;
//! `scripts/opencv-identify-bench.sh` runs both.
//!
//! ```text
//! cargo run --release -p slp-perception --example identify_frames -- render DIR [FRAMES] [SEED]
//! cargo run --release -p slp-perception --example identify_frames -- bench DIR [ROUNDS]
//! ```
//!
//! `render` writes `DIR/frame_NNN.png` and `DIR/truth.json`: per frame, per box, the top face's
//! image-space centre, length and breadth (pixels) and the angle of its length axis from `+u`
//! towards `+v` (radians), from the renderer's camera model (the projected corners of the top
//! face), never from slp's identification. `bench` times [`Identifier::identify_image_into`] on
//! every frame `ROUNDS` times (default 10) and prints p50 and p99 per frame, then recall, false
//! detections and the centre, size and angle errors.
//!
//! Scenes: 1-5 boxes of random sizes, headings and positions on the table, apart from each other,
//! the pusher (with its marker) in some frames, camera noise, blur and lighting falloff varied per
//! frame. The camera looks straight down, so a top face projects to a true rectangle.
#![allow(clippy::print_stdout)]

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use slp_hal::math::SplitMix64;
use slp_hal::{GrayFrame, PlanarPose};
use slp_perception::{Identification, Identifier, IdentifyConfig, identify_image, load_image};
use slp_sim::camera::{CameraModel, Renderer, Scene, SceneBox, ScenePusher};
use slp_sim::scenario::Scenario;

/// One box's truth in the image.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct TruthBox {
    center_px: [f64; 2],
    length_px: f64,
    breadth_px: f64,
    theta_rad: f64,
    /// Length equals breadth in the world: the angle is defined modulo pi/2.
    square: bool,
}

/// One frame's file and truth.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct TruthFrame {
    file: String,
    noise_std: f64,
    blur_px: f64,
    lighting_gradient: f64,
    boxes: Vec<TruthBox>,
}

/// `truth.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct Truth {
    /// How the truth was made, for whoever reads the file.
    note: String,
    frames: Vec<TruthFrame>,
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let result = match args.first().map(String::as_str) {
        Some("render") if args.len() >= 2 => {
            let n = parse_or(args.get(2), 48);
            let seed = parse_or(args.get(3), 1);
            n.and_then(|n| seed.and_then(|s| render(Path::new(&args[1]), n, s)))
        }
        Some("bench") if args.len() >= 2 => {
            parse_or(args.get(2), 10).and_then(|r| bench(Path::new(&args[1]), r))
        }
        _ => Err("usage: identify_frames render DIR [FRAMES] [SEED] | bench DIR [ROUNDS]".into()),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("identify_frames: {e}");
            ExitCode::FAILURE
        }
    }
}

fn parse_or<T: std::str::FromStr>(arg: Option<&String>, default: T) -> Result<T, String> {
    arg.map_or(Ok(default), |a| {
        a.parse().map_err(|_| format!("`{a}` is not a number"))
    })
}

/// A random scene on `s`'s table: boxes apart from each other and inside the image.
fn random_scene(rng: &mut SplitMix64, s: &Scenario, model: &CameraModel) -> Scene {
    let [x0, y0, x1, y1] = s.table.bounds();
    let n = 1 + (rng.next_u64() % 5) as usize;
    let mut boxes: Vec<SceneBox> = Vec::new();
    let mut tries = 0;
    while boxes.len() < n && tries < 2000 {
        tries += 1;
        let l = rng.range(0.05, 0.14);
        // Squares, or clearly oblong: a nearly square box has no length axis to score.
        let w = if rng.next_u64().is_multiple_of(5) {
            l
        } else {
            rng.range(0.035, 0.85 * l)
        };
        let h = rng.range(0.03, 0.08);
        let b = SceneBox {
            pose: PlanarPose::new(
                rng.range(x0 + 0.06, x1 - 0.06),
                rng.range(y0 + 0.06, y1 - 0.06),
                rng.range(-std::f64::consts::PI, std::f64::consts::PI),
            ),
            size_m: [l, w, h],
            base_z_m: 0.0,
        };
        let r = 0.5 * l.hypot(w);
        // Apart by 3 cm between circumscribed circles, so side faces never meet a neighbour.
        let apart = boxes.iter().all(|o| {
            let ro = 0.5 * o.size_m[0].hypot(o.size_m[1]);
            (o.pose.x_m - b.pose.x_m).hypot(o.pose.y_m - b.pose.y_m) > r + ro + 0.03
        });
        let seen = b.corners().iter().all(|c| {
            model
                .project(c)
                .is_some_and(|[u, v]| u > 8.0 && v > 8.0 && u < 632.0 && v < 472.0)
        });
        if apart && seen {
            boxes.push(b);
        }
    }
    // The pusher in half the frames, 10 cm clear of every box and above the table.
    let mut pusher = None;
    if rng.next_u64().is_multiple_of(2) {
        for _ in 0..100 {
            let p = Vector3::new(rng.range(x0, x1), rng.range(y0, y1), rng.range(0.05, 0.2));
            if boxes
                .iter()
                .all(|b| (b.pose.x_m - p.x).hypot(b.pose.y_m - p.y) > 0.1 + b.size_m[0])
            {
                pusher = Some(ScenePusher {
                    center_m: p,
                    radius_m: s.pusher.radius_m,
                });
                break;
            }
        }
    }
    Scene {
        boxes,
        pusher,
        stamp_ns: 0,
    }
}

/// The top face of `b` in the image: centre (mean of the projected corners), mean side lengths
/// and the length axis' angle.
fn truth_of(b: &SceneBox, model: &CameraModel) -> Option<TruthBox> {
    let c = b.corners();
    let mut p = [[0.0; 2]; 4];
    for (k, q) in p.iter_mut().enumerate() {
        *q = model.project(&c[4 + k])?;
    }
    let d = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).hypot(a[1] - b[1]);
    let s01 = (d(p[0], p[1]) + d(p[2], p[3])) / 2.0;
    let s12 = (d(p[1], p[2]) + d(p[3], p[0])) / 2.0;
    let (length_px, breadth_px, a, e) = if s01 >= s12 {
        (s01, s12, p[0], p[1])
    } else {
        (s12, s01, p[1], p[2])
    };
    Some(TruthBox {
        center_px: [
            p.iter().map(|q| q[0]).sum::<f64>() / 4.0,
            p.iter().map(|q| q[1]).sum::<f64>() / 4.0,
        ],
        length_px,
        breadth_px,
        theta_rad: slp_perception::identify::wrap_half_pi((e[1] - a[1]).atan2(e[0] - a[0])),
        square: (b.size_m[0] - b.size_m[1]).abs() < 1e-9,
    })
}

fn render(dir: &Path, frames: usize, seed: u64) -> Result<(), String> {
    let base = Scenario::builtin("three-boxes").map_err(|e| e.to_string())?;
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let mut rng = SplitMix64::new(seed);
    let mut truth = Truth {
        note: "top faces projected by the simulator's camera model; pixel (i, j) centred at \
               (i + 0.5, j + 0.5); theta from +u towards +v, in (-pi/2, pi/2]"
            .into(),
        frames: Vec::new(),
    };
    let mut frame = GrayFrame::default();
    for k in 0..frames {
        let mut s = base.clone();
        s.camera.noise_std = rng.range(0.0, 6.0);
        s.camera.blur_px = if k % 3 == 0 { 0.0 } else { rng.range(0.3, 1.0) };
        s.camera.lighting_gradient = if k % 2 == 0 {
            0.0
        } else {
            rng.range(0.0, 0.08)
        };
        let mut r = Renderer::new(&s.camera, &s.table, seed.wrapping_add(k as u64))
            .map_err(|e| e.to_string())?;
        let scene = random_scene(&mut rng, &s, r.model());
        r.render(&scene, &mut frame);
        let file = format!("frame_{k:03}.png");
        let path = dir.join(&file);
        image::save_buffer(
            &path,
            &frame.pixels,
            frame.width_px,
            frame.height_px,
            image::ExtendedColorType::L8,
        )
        .map_err(|e| format!("{}: {e}", path.display()))?;
        let boxes = scene
            .boxes
            .iter()
            .filter_map(|b| truth_of(b, r.model()))
            .collect();
        truth.frames.push(TruthFrame {
            file,
            noise_std: s.camera.noise_std,
            blur_px: s.camera.blur_px,
            lighting_gradient: s.camera.lighting_gradient,
            boxes,
        });
    }
    let json = serde_json::to_string_pretty(&truth).map_err(|e| e.to_string())?;
    let path = dir.join("truth.json");
    std::fs::write(&path, json).map_err(|e| format!("{}: {e}", path.display()))?;
    println!(
        "wrote {frames} frames ({} boxes) and truth.json to {}",
        truth.frames.iter().map(|f| f.boxes.len()).sum::<usize>(),
        dir.display()
    );
    Ok(())
}

fn read_truth(dir: &Path) -> Result<Truth, String> {
    let path = dir.join("truth.json");
    let text = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))
}

fn bench(dir: &Path, rounds: usize) -> Result<(), String> {
    let truth = read_truth(dir)?;
    let mut images = Vec::with_capacity(truth.frames.len());
    for f in &truth.frames {
        let path: PathBuf = dir.join(&f.file);
        images.push(load_image(&path).map_err(|e| e.to_string())?);
    }
    if images.is_empty() {
        return Err(format!("{}: truth.json lists no frames", dir.display()));
    }
    let cfg = IdentifyConfig::default();
    let mut identifier = Identifier::new();
    let mut out = Identification::default();
    let mut results: Vec<Vec<[f64; 5]>> = vec![Vec::new(); images.len()];
    let mut times_kept = Vec::new();
    let mut times_fresh = Vec::new();
    // The paper's steps alone, as OpenCV's pipeline runs them: no sub-pixel sides.
    let coarse_cfg = IdentifyConfig {
        refine: false,
        ..cfg
    };
    let mut coarse = Identification::default();
    let mut coarse_results: Vec<Vec<[f64; 5]>> = vec![Vec::new(); images.len()];
    let mut times_coarse = Vec::new();
    for round in 0..rounds.max(1) {
        for (k, img) in images.iter().enumerate() {
            let t = Instant::now();
            identifier
                .identify_image_into(img, &cfg, &mut out)
                .map_err(|e| e.to_string())?;
            times_kept.push(t.elapsed().as_secs_f64() * 1e3);
            let t = Instant::now();
            let fresh = identify_image(img, &cfg).map_err(|e| e.to_string())?;
            times_fresh.push(t.elapsed().as_secs_f64() * 1e3);
            if fresh != out {
                return Err(format!(
                    "{}: identify_image and Identifier differ",
                    truth.frames[k].file
                ));
            }
            let t = Instant::now();
            identifier
                .identify_image_into(img, &coarse_cfg, &mut coarse)
                .map_err(|e| e.to_string())?;
            times_coarse.push(t.elapsed().as_secs_f64() * 1e3);
            if round == 0 {
                results[k] = rects(&out);
                coarse_results[k] = rects(&coarse);
            }
        }
    }
    // The slowest frame by its median over the rounds (Identifier).
    let n = images.len();
    let slowest = (0..n)
        .map(|k| {
            let mut t: Vec<f64> = times_kept.iter().skip(k).step_by(n).copied().collect();
            (k, quantile(&mut t, 0.5))
        })
        .max_by(|a, b| a.1.total_cmp(&b.1));
    let score = Score::of(&truth, &results);
    println!(
        "slp ({} frames, {} boxes, {} rounds; times exclude decoding)",
        truth.frames.len(),
        score.truth,
        rounds.max(1)
    );
    print_header();
    print_row("slp Identifier (kept buffers)", &mut times_kept, &score);
    print_row("slp identify_image (fresh)", &mut times_fresh, &score);
    print_row(
        "slp paper steps only (no refine)",
        &mut times_coarse,
        &Score::of(&truth, &coarse_results),
    );
    if let Some((k, t)) = slowest {
        println!("slowest frame: {} ({t:.3} ms median)", truth.frames[k].file);
    }
    Ok(())
}

/// Each detection's `[u, v, length, breadth, theta]`.
fn rects(id: &Identification) -> Vec<[f64; 5]> {
    id.detections
        .iter()
        .map(|d| {
            let r = d.rect;
            [
                r.center_px[0],
                r.center_px[1],
                r.length_px,
                r.breadth_px,
                r.theta_rad,
            ]
        })
        .collect()
}

/// Errors of the detections against the truth. A truth box is found when a detection's centre
/// lies within half its breadth; each detection serves one truth box.
struct Score {
    truth: usize,
    found: usize,
    false_detections: usize,
    center: Vec<f64>,
    size: Vec<f64>,
    angle_deg: Vec<f64>,
}

impl Score {
    fn of(truth: &Truth, results: &[Vec<[f64; 5]>]) -> Self {
        let mut s = Score {
            truth: 0,
            found: 0,
            false_detections: 0,
            center: Vec::new(),
            size: Vec::new(),
            angle_deg: Vec::new(),
        };
        for (f, dets) in truth.frames.iter().zip(results) {
            let mut used = vec![false; dets.len()];
            for t in &f.boxes {
                s.truth += 1;
                let best = dets
                    .iter()
                    .enumerate()
                    .filter(|(i, _)| !used[*i])
                    .map(|(i, d)| {
                        let e = (d[0] - t.center_px[0]).hypot(d[1] - t.center_px[1]);
                        (i, e)
                    })
                    .min_by(|a, b| a.1.total_cmp(&b.1));
                let Some((i, e)) = best.filter(|(_, e)| *e <= t.breadth_px / 2.0) else {
                    continue;
                };
                used[i] = true;
                s.found += 1;
                let d = dets[i];
                s.center.push(e);
                s.size
                    .push((d[2] - t.length_px).abs().max((d[3] - t.breadth_px).abs()));
                let period = if t.square {
                    std::f64::consts::FRAC_PI_2
                } else {
                    std::f64::consts::PI
                };
                s.angle_deg
                    .push(slp_hal::math::angle_error(t.theta_rad, d[4], period).to_degrees());
            }
            s.false_detections += used.iter().filter(|u| !**u).count();
        }
        s
    }
}

/// The value at fraction `q` of `v` sorted (nearest rank); NaN for an empty `v`.
fn quantile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    slp_hal::math::percentile(v, q)
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

fn print_header() {
    println!(
        "{:<34} {:>8} {:>8} {:>9} {:>6} {:>13} {:>13} {:>13}",
        "pipeline", "p50 ms", "p99 ms", "recall", "false", "centre px", "size px", "angle deg"
    );
    println!(
        "{:<34} {:>8} {:>8} {:>9} {:>6} {:>13} {:>13} {:>13}",
        "", "", "", "", "", "mean / max", "mean / max", "mean / max"
    );
}

fn print_row(name: &str, times: &mut [f64], s: &Score) {
    let mut c = s.center.clone();
    let mut z = s.size.clone();
    let mut a = s.angle_deg.clone();
    println!(
        "{:<34} {:>8.3} {:>8.3} {:>4}/{:<4} {:>6} {:>6.3}/{:<6.3} {:>6.3}/{:<6.3} {:>6.3}/{:<6.3}",
        name,
        quantile(times, 0.5),
        quantile(times, 0.99),
        s.found,
        s.truth,
        s.false_detections,
        mean(&c),
        quantile(&mut c, 1.0),
        mean(&z),
        quantile(&mut z, 1.0),
        mean(&a),
        quantile(&mut a, 1.0),
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch_dir(name: &str) -> PathBuf {
        let dir =
            std::env::temp_dir().join(format!("identify-frames-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let _ = std::fs::create_dir_all(&dir);
        dir
    }

    #[test]
    fn a_missing_or_garbled_truth_file_is_a_clear_error() {
        let dir = scratch_dir("garbage");
        let missing = read_truth(&dir).err().unwrap_or_default();
        assert!(missing.contains("truth.json"), "{missing}");
        let _ = std::fs::write(dir.join("truth.json"), b"\x89PNG not json {");
        let binary = read_truth(&dir).err().unwrap_or_default();
        assert!(
            binary.contains("truth.json") && binary.contains("UTF-8"),
            "{binary}"
        );
        let _ = std::fs::write(dir.join("truth.json"), "{\"frames\": [1, 2]}");
        let garbled = read_truth(&dir).err().unwrap_or_default();
        assert!(
            garbled.contains("truth.json") && garbled.contains("line 1"),
            "{garbled}"
        );
        let _ = std::fs::write(dir.join("truth.json"), r#"{"note": "", "frames": []}"#);
        let empty = bench(&dir, 1).err().unwrap_or_default();
        assert!(empty.contains("lists no frames"), "{empty}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_garbled_frame_is_a_clear_error() {
        let dir = scratch_dir("frame");
        let truth = r#"{"note": "", "frames": [{"file": "frame_000.png", "noise_std": 0,
            "blur_px": 0, "lighting_gradient": 0, "boxes": []}]}"#;
        let _ = std::fs::write(dir.join("truth.json"), truth);
        let _ = std::fs::write(dir.join("frame_000.png"), b"not a png at all");
        let e = bench(&dir, 1).err().unwrap_or_default();
        assert!(e.contains("frame_000.png"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// The accuracy of the sub-pixel sides on the frames of the side-by-side table
    /// (`render DIR 48 1`; `docs/perception-speed-notes.md`): every box found, no false one, the
    /// centre within half a pixel, the mean errors no worse than those of the refinement that
    /// sampled every profile in full (centre 0.131 px, size 0.344 px, angle 0.073 degrees) with
    /// a few per cent on the centre and size, and the maxima within a few per cent of theirs
    /// (size 1.215 px, angle 0.611 degrees). Fewer profile lines along a side (one in 3 px), a
    /// coarser step along them (0.5 px), or the table's level from a single sample each fail it.
    #[test]
    fn the_tables_frames_keep_their_accuracy() {
        let dir = scratch_dir("accuracy");
        assert_eq!(render(&dir, 48, 1), Ok(()));
        let truth = read_truth(&dir).unwrap_or_else(|e| panic!("{e}"));
        let mut identifier = Identifier::new();
        let mut out = Identification::default();
        let cfg = IdentifyConfig::default();
        let results: Vec<Vec<[f64; 5]>> = truth
            .frames
            .iter()
            .map(|f| {
                let img = load_image(&dir.join(&f.file)).unwrap_or_else(|e| panic!("{e}"));
                identifier
                    .identify_image_into(&img, &cfg, &mut out)
                    .unwrap_or_else(|e| panic!("{e}"));
                rects(&out)
            })
            .collect();
        let _ = std::fs::remove_dir_all(&dir);
        let mut s = Score::of(&truth, &results);
        assert_eq!((s.found, s.truth, s.false_detections), (139, 139, 0));
        let worst = |v: &mut Vec<f64>| quantile(v, 1.0);
        let got = [
            mean(&s.center),
            worst(&mut s.center),
            mean(&s.size),
            worst(&mut s.size),
            mean(&s.angle_deg),
            worst(&mut s.angle_deg),
        ];
        let bound = [0.135, 0.5, 0.355, 1.25, 0.073, 0.65];
        assert!(got.iter().zip(&bound).all(|(g, b)| g <= b), "{got:?}");
    }

    #[test]
    fn rendered_frames_are_scored_against_their_truth() {
        let dir = scratch_dir("render");
        assert_eq!(render(&dir, 3, 5), Ok(()));
        let truth = read_truth(&dir).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(truth.frames.len(), 3);
        assert!(truth.frames.iter().all(|f| !f.boxes.is_empty()));
        assert_eq!(bench(&dir, 1), Ok(()));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
