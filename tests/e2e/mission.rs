//! `slp run`, the whole mission, through the binary: the built-in three-box scenario succeeds in
//! the simulator (as the camera sees it and in the simulator's truth), the run repeats bit for
//! bit with one seed, the report directory holds its files, and bad input is refused with a
//! clear message and exit status 2.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::process::Command;

use super::slp;
use std::time::Duration;

fn run_json(extra: &[&str]) -> (serde_json::Value, String) {
    let mut args = vec!["run", "--json"];
    args.extend_from_slice(extra);
    let o = slp(&args);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(
        o.status.success(),
        "slp run {extra:?} failed ({:?}):\n{err}\nstdout:\n{}",
        o.status,
        String::from_utf8_lossy(&o.stdout)
    );
    (serde_json::from_slice(&o.stdout).unwrap(), err)
}

#[test]
fn three_boxes_reach_their_goals_and_the_run_repeats_bit_for_bit() {
    let dir = std::env::temp_dir().join(format!("slp-run-report-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    // The second run of the same seed, side by side with the first (the comparison is below).
    let (a, err, b) = std::thread::scope(|s| {
        let second = s.spawn(|| run_json(&["--no-report"]).0);
        let (a, err) = run_json(&["--report", dir.to_str().unwrap()]);
        (a, err, second.join().unwrap())
    });
    // Quiet with --json: no progress, no node log lines.
    assert!(
        !err.contains("slp control:") && !err.contains("slp run: push"),
        "{err}"
    );
    assert_eq!(a["scenario"], "three-boxes");
    assert_eq!(a["success"], true, "{a:#}");
    let pushes = a["pushes"].as_u64().unwrap();
    assert!(pushes > 0 && pushes <= 60, "pushes {pushes}");
    let boxes = a["boxes"].as_array().unwrap();
    assert_eq!(boxes.len(), 3);
    for b in boxes {
        assert!(b["final_error_m"].as_f64().unwrap() <= 0.01, "{b}");
        assert!(b["final_error_rad"].as_f64().unwrap() <= 0.087, "{b}");
        let c = b["c"].as_f64().unwrap();
        assert!(c > 0.0 && c < 0.2, "learned c {c}");
    }
    // The simulator's truth agrees with what the camera saw (within the camera's error).
    let truth = &a["truth"];
    for t in truth["boxes"].as_array().unwrap() {
        assert!(t["final_error_m"].as_f64().unwrap() <= 0.013, "{t}");
        assert!(t["final_error_rad"].as_f64().unwrap() <= 0.11, "{t}");
        // Every box still stands on its bottom face.
        assert!(t["final_tilt_rad"].as_f64().unwrap() < 0.01, "{t}");
    }
    let cal = a["calibration_error_m"].as_f64().unwrap();
    assert!(cal < 0.003, "calibration error {cal}");
    assert!(a["control"]["max_tracking_error_m"].as_f64().unwrap() < 0.005);
    assert!(a["control"]["min_pusher_height_m"].as_f64().unwrap() > 0.014);
    for f in [
        "report.json",
        "start.png",
        "final.png",
        "paths.png",
        "learning.png",
        "pushes.png",
    ] {
        let p = dir.join(f);
        let len = std::fs::metadata(&p)
            .unwrap_or_else(|e| panic!("{}: {e}", p.display()))
            .len();
        assert!(len > 1000, "{} is {len} bytes", p.display());
    }
    let saved: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap();
    assert_eq!(saved["run"]["pushes"], a["pushes"]);
    assert_eq!(
        (
            saved["format_version"].as_u64(),
            a["format_version"].as_u64()
        ),
        (Some(1), Some(1))
    );
    // The pushes as a push log: one line per push, each refitted by `slp learn --from`.
    let log = dir.join("pushes.jsonl");
    let lines = slp_planner::push_log::parse(&std::fs::read_to_string(&log).unwrap()).unwrap();
    assert_eq!(lines.len() as u64, pushes);
    for (l, h) in lines
        .iter()
        .zip(saved["mission"]["exec"]["history"].as_array().unwrap())
    {
        assert_eq!(l.box_id, h["box_id"].as_u64().unwrap());
        assert!(l.force.is_some() && l.pusher.path.len() > 50, "{l:?}");
    }
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_slp"))
        .args(["learn", "--from", log.to_str().unwrap(), "--json"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let fit: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(fit["pushes"].as_array().unwrap().len() as u64, pushes);

    // Same seed: the same run, bit for bit (wall time and the report path aside).
    let (mut a, mut b) = (a, b);
    for v in [&mut a, &mut b] {
        let o = v.as_object_mut().unwrap();
        o.remove("wall_time_s");
        o.remove("report_dir");
    }
    assert_eq!(a, b, "two runs with one seed differ");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The mission through the LWA3 driver on the simulated lab (`--backend lwa3 --can sim-lab`):
/// 250 Hz over the emulated bus, the emulated modules' joints the simulator's arm, the push force
/// from their motor currents. One box reaches its goal in the simulator's truth, and the run
/// repeats bit for bit with one seed.
#[test]
fn one_box_reaches_its_goal_through_the_lwa3_driver_on_the_simulated_lab() {
    let args = [
        "--scenario",
        "one-box",
        "--backend",
        "lwa3",
        "--can",
        "sim-lab",
        "--no-report",
    ];
    let (a, b) = std::thread::scope(|s| {
        let second = s.spawn(|| run_json(&args).0);
        (run_json(&args).0, second.join().unwrap())
    });
    assert_eq!(a["success"], true, "{a:#}");
    let t = &a["truth"]["boxes"][0];
    assert!(t["final_error_m"].as_f64().unwrap() <= 0.013, "{t}");
    assert!(t["final_error_rad"].as_f64().unwrap() <= 0.11, "{t}");
    assert!(a["control"]["fault"].is_null(), "{a:#}");
    let (mut a, mut b) = (a, b);
    for v in [&mut a, &mut b] {
        v.as_object_mut().unwrap().remove("wall_time_s");
    }
    assert_eq!(a, b, "two runs on the simulated lab with one seed differ");
}

/// The lab path's first promise: three-boxes through the LWA3 driver on the simulated lab, the
/// stack knowing only a lab file (sizes and goals, no start, mass or friction: perception tells
/// the boxes apart by size), against the simulator's arm knowing the same file. Both reach every
/// goal in the simulator's truth, and the lab needs at most 1.5 times the simulator's pushes.
#[test]
fn three_boxes_from_a_lab_file_without_starts_solve_on_the_simulated_lab_and_the_simulator() {
    let lab_file = concat!(env!("CARGO_MANIFEST_DIR"), "/docs/lab/three-boxes.toml");
    let common = [
        "--scenario",
        "three-boxes",
        "--lab",
        lab_file,
        "--no-report",
    ];
    let lab_args: Vec<&str> = common
        .iter()
        .copied()
        .chain(["--backend", "lwa3", "--can", "sim-lab"])
        .collect();
    let ((lab, lab_err), sim) = std::thread::scope(|s| {
        let sim = s.spawn(|| run_json(&common).0);
        (run_json(&lab_args), sim.join().unwrap())
    });
    assert!(lab_err.is_empty(), "quiet with --json: {lab_err}");
    for (what, r) in [("simulated lab", &lab), ("simulator", &sim)] {
        assert_eq!(r["success"], true, "{what}: {r:#}");
        assert_eq!(r["lab"], "three-boxes-lab", "{what}");
        for t in r["truth"]["boxes"].as_array().unwrap() {
            assert!(t["final_error_m"].as_f64().unwrap() <= 0.013, "{what}: {t}");
            assert!(
                t["final_error_rad"].as_f64().unwrap() <= 0.11,
                "{what}: {t}"
            );
        }
    }
    let (p_lab, p_sim) = (
        lab["pushes"].as_u64().unwrap(),
        sim["pushes"].as_u64().unwrap(),
    );
    println!("pushes: simulated lab {p_lab}, simulator {p_sim}");
    assert!(
        2 * p_lab <= 3 * p_sim,
        "lab {p_lab} pushes, simulator {p_sim}"
    );
    assert!(lab["control"]["fault"].is_null(), "{lab:#}");
}

/// A lab file whose box is not on the table: the first look does not match it, the mission
/// stops before any push with the fault status, and the log says which box and why.
#[test]
fn a_lab_file_the_camera_does_not_match_stops_the_mission_saying_why() {
    let dir = std::env::temp_dir().join(format!("slp-lab-mismatch-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let lab = dir.join("wrong-size.toml");
    // one-box's box is 10 x 6 cm; the file says 20 x 15.
    std::fs::write(
        &lab,
        "[table]\ncenter = [0.45, 0.0]\nsize = [0.50, 0.70]\n\
         [[box]]\nsize = [0.20, 0.15, 0.05]\ngoal = [0.50, 0.10, 0.0]\n",
    )
    .unwrap();
    let o = slp(&[
        "run",
        "--scenario",
        "one-box",
        "--lab",
        lab.to_str().unwrap(),
        "--no-report",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(3), "{err}");
    assert!(
        err.contains("box 0 (200 x 150 x 50 mm) fits no detection"),
        "{err}"
    );
    assert!(err.contains("do not match the lab file"), "{err}");
    assert!(
        !err.contains("slp run: push"),
        "no push before the match: {err}"
    );
}

/// The built-in `hinged-pair` (two boxes 5 mm apart, hinged; the planner is not told): the
/// exploratory pushes reveal the hinge, the executor plans with it, and both boxes reach their
/// goals. The anchor the camera found is within 1 cm of the simulator's true one, found within
/// the first 4 pushes that moved the pair.
#[test]
fn the_hinged_pair_is_detected_and_both_boxes_reach_their_goals() {
    let dir = std::env::temp_dir().join(format!("slp-run-hinged-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let (a, _) = run_json(&[
        "--scenario",
        "hinged-pair",
        "--report",
        dir.to_str().unwrap(),
    ]);
    assert_eq!(a["success"], true, "{a:#}");
    let detected = a["hinges_detected"].as_array().unwrap();
    assert_eq!(detected.len(), 1, "{a:#}");
    assert_eq!(detected[0]["boxes"], serde_json::json!([0, 1]));
    let truth = &a["truth"]["hinges"][0];
    let err = truth["detected_anchor_error_m"].as_f64().unwrap();
    assert!(err < 0.01, "anchor error {err}");
    let pushes = truth["pair_pushes_to_detect"].as_u64().unwrap();
    assert!((1..=4).contains(&pushes), "{truth}");
    // The pair's own filter learned from its members' pushes after the hinge was adopted.
    let pairs = a["pairs_learned"].as_array().unwrap();
    assert_eq!(pairs.len(), 1, "{a:#}");
    assert_eq!(pairs[0]["boxes"], serde_json::json!([0, 1]));
    assert!(pairs[0]["pushes"].as_u64().unwrap() >= 1, "{}", pairs[0]);
    assert!(pairs[0]["load_ratio"].as_f64().unwrap() > 0.0);
    // The simulator's truth agrees with what the camera saw (within the camera's error: the
    // observed success may be a hair inside the tolerance while the truth is a hair outside).
    for t in a["truth"]["boxes"].as_array().unwrap() {
        assert!(t["final_error_m"].as_f64().unwrap() <= 0.013, "{t}");
        assert!(t["final_error_rad"].as_f64().unwrap() <= 0.11, "{t}");
    }
    // The report directory holds the pictures (and no learning curve: a hinged box's pushes
    // are not learned from as a single box's).
    for f in ["report.json", "start.png", "final.png", "paths.png"] {
        assert!(dir.join(f).exists(), "{f} missing");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Two TERMs a moment apart in the middle of the pushes (what `timeout(1)` sends): the run stops
/// the arm and still prints its report, with the stop as its result.
#[test]
fn two_sigterms_stop_the_run_and_its_report_is_printed() {
    use std::io::{BufRead, Read};
    let mut child = Command::new(env!("CARGO_BIN_EXE_slp"))
        .args(["run", "--no-report"])
        .env("IOX2_LOG_LEVEL", "Error")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let pid = i32::try_from(child.id()).unwrap();
    let mut err = std::io::BufReader::new(child.stderr.take().unwrap());
    let mut log = String::new();
    loop {
        let mut line = String::new();
        let n = err.read_line(&mut line).unwrap();
        assert!(n > 0, "the run ended before its second push:\n{log}");
        log.push_str(&line);
        if line.contains("slp run: push   2/") {
            break;
        }
    }
    for pause in [Duration::ZERO, Duration::from_millis(50)] {
        std::thread::sleep(pause);
        // SAFETY: kill(2) on our own child's pid.
        assert_eq!(unsafe { libc::kill(pid, libc::SIGTERM) }, 0);
    }
    let mut rest = String::new();
    err.read_to_string(&mut rest).unwrap();
    let out = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    // Stopped by SIGTERM after the arm was halted: 128 + 15.
    assert_eq!(
        out.status.code(),
        Some(143),
        "{:?}\n{rest}\n{stdout}",
        out.status
    );
    // Stopped during a push ("shut down while the arm was moving") or a plan ("while planning").
    let result = stdout
        .lines()
        .find(|l| l.starts_with("result"))
        .unwrap_or("");
    assert!(result.contains("stopped:"), "{stdout}");
    assert!(stdout.contains("pushes"), "{stdout}");
}

#[test]
fn bad_input_is_refused_with_a_clear_message() {
    let o = slp(&["run", "--scenario", "no-such-scenario"]);
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("no-such-scenario"), "{e}");

    let o = slp(&["run", "--backend", "lwa3"]);
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("camera") && e.contains("--scripted"), "{e}");

    let o = slp(&["run", "--seed", "minus-one"]);
    assert_eq!(o.status.code(), Some(2));
    let o = slp(&["run", "--report", "x", "--no-report"]);
    assert_eq!(o.status.code(), Some(2));

    let f = std::env::temp_dir().join(format!("slp-run-not-a-dir-{}", std::process::id()));
    std::fs::write(&f, "a file").unwrap();
    let o = slp(&["run", "--report", f.join("sub").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("report directory"), "{e}");
    let _ = std::fs::remove_file(&f);
}
