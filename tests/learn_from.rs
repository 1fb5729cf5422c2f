//! `slp learn --from`: a push log fitted push by push. The log here is made by the planner's
//! Coulomb reference (a box on its four corners, pushed along straight lines with pusher
//! friction): a different law from the viscous learner's, so the test holds the learner to a
//! physics it was not written as.
#![allow(clippy::unwrap_used)]

#[path = "common/bin.rs"]
mod bin;
use bin::{slp, temp_file};

use slp_hal::PlanarPose;
use slp_planner::push_log::{self, LogPose, LogPusher, LogSize, LoggedPush};
use slp_planner::{BoxSize, CoulombPatch, logged_push};

const LENGTH_M: f64 = 0.09;
const BREADTH_M: f64 = 0.06;
const RADIUS_M: f64 = 0.012;

/// Pushes of one box on its corners: each a straight pusher line in body axes (from, to),
/// from where the last push left it.
fn corner_box_log() -> Vec<LoggedPush> {
    let (hl, hb) = (0.5 * LENGTH_M, 0.5 * BREADTH_M);
    let corners = [[hl, hb], [-hl, hb], [-hl, -hb], [hl, -hb]].map(|c| [0.9 * c[0], 0.9 * c[1]]);
    let law = CoulombPatch::equal_points(&corners, 0.4, 0.3 * 9.81).unwrap();
    let size = BoxSize::new(LENGTH_M, BREADTH_M);
    let r = RADIUS_M + 0.01;
    // (from, to) in body axes of the box's pose at the push's start.
    let lines = [
        ([-hl - r, 0.012], [-hl + 0.03, 0.012]),
        ([0.015, -hb - r], [0.015, -hb + 0.03]),
        ([hl + r, -0.01], [hl - 0.035, -0.01]),
        ([-0.02, hb + r], [-0.02, hb - 0.03]),
        ([-hl - r, -0.015], [-hl + 0.035, -0.015]),
        ([0.0, -hb - r], [0.0, -hb + 0.03]),
        ([-hl - r, 0.02], [-hl + 0.03, 0.02]),
    ];
    let mut pose = PlanarPose::new(0.45, -0.05, 0.4);
    let mut out = Vec::new();
    for (a, b) in lines {
        let (wa, wb) = (pose.transform_point(a), pose.transform_point(b));
        let len = (wb[0] - wa[0]).hypot(wb[1] - wa[1]);
        let n = (len / 0.02 / 0.01).ceil() as usize;
        let path: Vec<[f64; 3]> = (0..=n)
            .map(|k| {
                let f = k as f64 / n as f64;
                [
                    f * len / 0.02,
                    wa[0] + f * (wb[0] - wa[0]),
                    wa[1] + f * (wb[1] - wa[1]),
                ]
            })
            .collect();
        let plan = logged_push(pose, size, RADIUS_M, &path, 0.3)
            .unwrap()
            .unwrap();
        let end = plan.track.simulate(&law, &plan.push, 0.3).unwrap().pose;
        out.push(LoggedPush {
            format_version: slp_planner::push_log::PUSH_LOG_FORMAT_VERSION,
            box_id: 3,
            size: LogSize {
                length_m: LENGTH_M,
                breadth_m: BREADTH_M,
                height_m: 0.05,
            },
            start: LogPose::from(pose),
            end: LogPose::from(end),
            pusher: LogPusher {
                radius_m: RADIUS_M,
                path,
            },
            force: None,
            source: Some("slp_planner::CoulombPatch on four corners, pusher friction 0.3".into()),
        });
        pose = end;
    }
    out
}

#[test]
fn a_coulomb_log_is_fitted_push_by_push_and_its_later_pushes_are_predicted() {
    let log = corner_box_log();
    let p = temp_file("corners.jsonl", &push_log::to_jsonl(&log).unwrap());
    let dir = p.with_file_name("corners-report");
    let o = slp(&[
        "learn",
        "--from",
        p.to_str().unwrap(),
        "--json",
        "--report",
        dir.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let pushes = r["pushes"].as_array().unwrap();
    assert_eq!(pushes.len(), log.len());
    assert_eq!(r["boxes"], 1);
    for (k, p) in pushes.iter().enumerate() {
        assert_eq!(p["push"], k + 1);
        assert_eq!(p["line"], k + 1);
        assert_eq!(p["touched"], true);
        assert!(p["learned"]["c_m"].as_f64().unwrap() > 0.0);
    }
    // The observed pose is the log's end.
    assert!((pushes[6]["observed"]["x_m"].as_f64().unwrap() - log[6].end.x_m).abs() < 1e-12);
    // Scored from the third push on; what the prior predicts of the first is worse than what
    // the learned model predicts later.
    assert_eq!(r["scored"]["pushes"], 5);
    let median = r["scored"]["median_m"].as_f64().unwrap();
    let first = pushes[0]["error_m"].as_f64().unwrap();
    assert!(median < 0.004, "median {median}");
    assert!(median < first, "median {median} vs first {first}");
    // The report: the same JSON, and the picture of every push.
    let saved: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("learn.json")).unwrap()).unwrap();
    assert_eq!(saved, r);
    let png = image::open(dir.join("pushes.png")).unwrap();
    assert_eq!(png.width(), 1200);
}

#[test]
fn a_push_that_misses_the_box_is_predicted_as_no_motion() {
    let mut log = corner_box_log();
    log.truncate(1);
    // The pusher passes 20 cm beside the box: the box stays.
    for s in &mut log[0].pusher.path {
        s[2] += 0.2;
    }
    log[0].end = log[0].start;
    let p = temp_file("miss.jsonl", &push_log::to_jsonl(&log).unwrap());
    let o = slp(&["learn", "--from", p.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["pushes"][0]["touched"], false);
    assert_eq!(r["pushes"][0]["error_m"], 0.0);
}

#[test]
fn a_bad_log_is_refused_with_its_line_and_field() {
    let log = corner_box_log();
    let mut text = push_log::to_jsonl(&log[..2]).unwrap();
    text.push_str(
        &push_log::to_jsonl(&log[2..3])
            .unwrap()
            .replace("\"radius_m\":0.012", "\"radius_m\":-1"),
    );
    let p = temp_file("bad.jsonl", &text);
    let o = slp(&["learn", "--from", p.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("line 3: pusher.radius_m: -1 must be > 0"), "{e}");
    let o = slp(&["learn", "--from", "/nonexistent/log.jsonl"]);
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn an_unknown_estimator_is_refused_and_so_are_simulator_flags() {
    let p = temp_file(
        "one.jsonl",
        &push_log::to_jsonl(&corner_box_log()[..1]).unwrap(),
    );
    let o = slp(&[
        "learn",
        "--from",
        p.to_str().unwrap(),
        "--estimator",
        "load-shift",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("invalid value 'load-shift'"));
    let o = slp(&["learn", "--from", p.to_str().unwrap(), "--box", "1"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("cannot be used with"));
}
