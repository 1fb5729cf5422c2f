//! `slp run --fault`: every injected fault gets the reaction the README's operations section
//! specifies, through the real binary and the whole stack (control, perception and planner
//! nodes over iceoryx2; the simulator or the emulated LWA3 under them).
//!
//! - Faults that stop the run (HAL stall, module error, CAN ack lost / late / corrupted) halt
//!   the arm in the cycle the watchdog or the driver sees them, name the cause, and exit 3; the
//!   pusher never goes below the table.
//! - Faults the mission carries (a knocked box, dropped / noisy / occluded frames, a bad
//!   trajectory instead of a push) let it reach its goals: the bad trajectory is refused by the
//!   control node and replanned around, missing boxes are asked for again, the knock is applied.
//! - A fault the backend cannot take is bad input (exit 2), refused before anything starts.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::process::{Command, Output};

fn slp(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_slp"))
        .args(args)
        .output()
        .expect("slp runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn json(o: &Output) -> serde_json::Value {
    serde_json::from_slice(&o.stdout).unwrap_or_else(|e| {
        panic!(
            "no JSON on stdout ({e}); stderr:\n{}",
            String::from_utf8_lossy(&o.stderr)
        )
    })
}

/// The scripted push through the nodes, with one fault 4 s in (the arm is moving then).
#[test]
fn faults_that_stop_the_run_halt_the_arm_name_the_cause_and_exit_3() {
    let cases: [(&[&str], &str, &str); 7] = [
        (&["--backend", "lwa3"], "can-ack-lost:3@4", "timeout"),
        (&["--backend", "lwa3"], "can-ack-late:2@4", "timeout"),
        (&["--backend", "lwa3"], "can-corrupt:5@4", "communication"),
        (&["--backend", "lwa3"], "module-error:6@4", "device fault"),
        (
            &["--backend", "lwa3"],
            "hal-stall:4",
            "did not advance for 5 ticks",
        ),
        (&[], "hal-stall:4", "did not advance for 5 ticks"),
        (&[], "module-error:3@4", "device fault"),
    ];
    for (backend, fault, says) in cases {
        let mut args = vec!["run", "--scripted", "--json", "--scenario", "one-box"];
        args.extend_from_slice(backend);
        args.extend_from_slice(&["--fault", fault]);
        let o = slp(&args);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(3), "{fault} {backend:?}: {err}");
        assert!(
            err.contains(says) && err.contains("the arm was halted"),
            "{fault} {backend:?}: {err}"
        );
        let r = json(&o);
        // It stopped in the approach, 4 s in (the emulated bus's clock starts a few tens of
        // milliseconds before the loop's, at configuration): long before the push's 13 s.
        let t = r["sim_time_s"].as_f64().unwrap();
        assert!((3.9..4.1).contains(&t), "{fault}: stopped at {t} s");
        let z = r["min_pusher_height_m"].as_f64().unwrap();
        assert!(z > 0.015, "{fault}: pusher down to {z} m");
    }
}

#[test]
fn a_stall_mid_mission_ends_the_run_with_a_fault_and_a_report() {
    // one-box: calibration and survey take the first 95 s or so of simulated time, its two
    // pushes run to about 110 s; at 103 s the first is done and the second under way.
    let o = slp(&[
        "run",
        "--scenario",
        "one-box",
        "--json",
        "--no-report",
        "--fault",
        "hal-stall:103",
    ]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(3), "{err}");
    let r = json(&o);
    assert_eq!(r["success"], false);
    assert_eq!(r["stop"]["reason"], "fault", "{r}");
    let fault = r["control"]["fault"].as_str().unwrap();
    assert!(
        fault.contains("watchdog") && fault.contains("halted"),
        "{fault}"
    );
    assert_eq!(r["control"]["faults_taken"]["hal_fault"], true);
    let t = r["sim_time_s"].as_f64().unwrap();
    assert!((103.0..103.1).contains(&t), "stopped at {t} s");
    assert!(r["pushes"].as_u64().unwrap() >= 1, "{r}");
}

#[test]
fn faults_the_mission_carries_let_it_reach_its_goals() {
    let dir = std::env::temp_dir().join(format!("slp-faults-{}", std::process::id()));
    let o = slp(&[
        "run",
        "--scenario",
        "one-box",
        "--report",
        dir.to_str().unwrap(),
        "--fault",
        "knock:0@70",
        "--fault",
        "camera-occlude:4",
        "--fault",
        "camera-drop:3",
        "--fault",
        "camera-noise:8",
        "--fault",
        "bad-trajectory",
    ]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(0), "{err}");
    let file: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("report.json")).unwrap()).unwrap();
    let r = &file["run"];
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(r["success"], true, "{r}");
    assert_eq!(r["truth"]["success"], true, "{r}");
    // The bad trajectory: refused by the control node's check, never run, replanned around.
    assert_eq!(r["control"]["trajectories_refused"], 1, "{r}");
    assert!(
        err.contains("injected fault: sending a trajectory Table"),
        "{err}"
    );
    assert!(err.contains("below the minimum"), "{err}");
    assert!(r["replans"].as_u64().unwrap() >= 1);
    assert!(r["control"]["fault"].is_null());
    // The knock was applied; the occluded frames were asked for again.
    assert_eq!(r["control"]["faults_taken"]["knocks"], 1, "{r}");
    assert!(err.contains("asking again"), "{err}");
    let z = r["control"]["min_pusher_height_m"].as_f64().unwrap();
    assert!(z > 0.015, "pusher down to {z} m");
}

#[test]
fn faults_the_backend_cannot_take_are_refused_before_anything_starts() {
    for (args, says) in [
        (
            &["run", "--fault", "knock:3"][..],
            "no box 3: the scenario has 3",
        ),
        (
            &["run", "--fault", "can-corrupt"][..],
            "--backend lwa3 --can emulated",
        ),
        (
            &["run", "--scripted", "--backend", "lwa3", "--fault", "knock"][..],
            "emulated LWA3 has no boxes",
        ),
        (
            &[
                "run",
                "--scripted",
                "--backend",
                "lwa3",
                "--can",
                "can0",
                "--fault",
                "hal-stall",
            ][..],
            "never into a real arm",
        ),
        (
            &["run", "--fault", "wobble"][..],
            "unknown fault \"wobble\"",
        ),
        (&["run", "--fault", "knock:1@-5"][..], "not a time"),
        (&["run", "--fault", ""][..], "no fault name"),
    ] {
        let o = slp(args);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(says), "{args:?}: {err}");
        assert!(
            !err.contains("mission on"),
            "{args:?} started a node: {err}"
        );
    }
}

#[test]
fn a_cpu_hog_changes_nothing_in_lockstep() {
    // Lockstep time is the simulator's: busy threads beside the stack slow the wall clock only.
    // (With --realtime the loop counts the deadlines it misses; that figure is for `slp soak` and
    // `slp bench loop --stress`, not for a test on a shared machine.)
    let run = |extra: &[&str]| {
        let mut args = vec!["run", "--scripted", "--json", "--scenario", "one-box"];
        args.extend_from_slice(extra);
        let o = slp(&args);
        assert_eq!(o.status.code(), Some(0), "{extra:?}: {}", stderr(&o));
        let mut r = json(&o);
        r.as_object_mut().unwrap().remove("wall_time_s");
        r
    };
    let calm = run(&[]);
    let loaded = run(&["--fault", "cpu-hog:2"]);
    assert_eq!(calm, loaded);
    assert_eq!(loaded["overruns"], 0);
}
