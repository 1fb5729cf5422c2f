//! The scripted push end to end, with the real stack in lockstep with the simulator: the bounds
//! the foundation promises, and bit-for-bit repeatability.
#![allow(clippy::unwrap_used)]

use std::process::Command;

use slp::runtime::rig::RigOptions;
use slp::runtime::track::track;
use slp_sim::scenario::Scenario;

#[test]
fn scripted_push_tracks_within_2mm_stays_above_the_table_and_moves_the_box_4_to_6_cm() {
    for name in ["three-boxes", "one-box"] {
        let scenario = Scenario::builtin(name).unwrap();
        let (report, summary) = track(&scenario, &RigOptions::default()).unwrap();
        assert!(summary.fault.is_none(), "{name}: {:?}", summary.fault);
        assert_eq!(summary.trajectories_done, 1, "{name}: {summary:?}");
        assert!(
            report.max_tracking_error_m < 0.002,
            "{name}: tracking error {}",
            report.max_tracking_error_m
        );
        let min_z = scenario.pusher.radius_m;
        assert!(
            report.min_pusher_height_m > min_z,
            "{name}: pusher dipped to {}",
            report.min_pusher_height_m
        );
        let moved = report.box_displacement_m.unwrap();
        assert!(
            (0.04..=0.06).contains(&moved),
            "{name}: box moved {moved} m"
        );
        assert_eq!(report.overruns, 0);
        assert!(
            (report.loop_rate_hz - 1000.0).abs() < 1e-6,
            "{}",
            report.loop_rate_hz
        );
    }
}

fn track_json(seed: &str) -> serde_json::Value {
    let o = Command::new(env!("CARGO_BIN_EXE_slp"))
        .args(["track", "--json", "--seed", seed])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let mut v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let obj = v.as_object_mut().unwrap();
    assert!(
        obj.remove("wall_time_s").is_some(),
        "the report must carry wall_time_s"
    );
    v
}

#[test]
fn same_seed_same_bytes() {
    let a = track_json("11");
    let b = track_json("11");
    assert_eq!(
        serde_json::to_string(&a).unwrap(),
        serde_json::to_string(&b).unwrap()
    );
    for key in [
        "max_tracking_error_m",
        "min_pusher_height_m",
        "box_displacement_m",
        "loop_rate_hz",
        "overruns",
        "p99_period_error_us",
        "sim_time_s",
    ] {
        assert!(a.get(key).is_some(), "missing {key}");
    }
}

#[test]
fn scripted_push_on_the_emulated_lwa3_through_slp_track() {
    let o = Command::new(env!("CARGO_BIN_EXE_slp"))
        .args([
            "track",
            "--json",
            "--backend",
            "lwa3",
            "--can",
            "emulated",
            "--scenario",
            "one-box",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["backend"], "lwa3");
    assert!(
        v["box_displacement_m"].is_null(),
        "the LWA3 cannot know the box: {v}"
    );
    let err = v["max_tracking_error_m"].as_f64().unwrap();
    assert!(err < 0.002, "tracking error {err} m");
    // The bus rate, give or take the cycles the emulated bus stretches when a reply queues
    // behind the host's frames (deterministic in lockstep).
    assert!(
        (v["loop_rate_hz"].as_f64().unwrap() - 250.0).abs() < 0.5,
        "{v}"
    );
}

#[test]
fn slp_run_over_the_nodes_drives_the_emulated_lwa3() {
    let o = Command::new(env!("CARGO_BIN_EXE_slp"))
        .args([
            "run",
            "--scripted",
            "--json",
            "--backend",
            "lwa3",
            "--can",
            "emulated",
            "--scenario",
            "one-box",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["backend"], "lwa3");
    assert!(v["box_displacement_m"].is_null(), "{v}");
    let err = v["max_tracking_error_m"].as_f64().unwrap();
    assert!(err < 0.002, "tracking error {err} m");
}
