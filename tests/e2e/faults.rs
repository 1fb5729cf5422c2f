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
//!   A push knocked far off its prediction is not learned from and is replanned.
//! - A camera gone dark mid-mission: asked 3 times per look, looked at 3 times, then a fault.
//! - A CPU hog changes nothing in lockstep, scripted push or mission.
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

/// `slp run --json` of the one-box mission, without its wall time.
fn mission_json(extra: &[&str]) -> serde_json::Value {
    let mut args = vec!["run", "--json", "--no-report", "--scenario", "one-box"];
    args.extend_from_slice(extra);
    let o = slp(&args);
    assert_eq!(o.status.code(), Some(0), "{extra:?}: {}", stderr(&o));
    let mut r = json(&o);
    r.as_object_mut().unwrap().remove("wall_time_s");
    r
}

#[test]
fn a_cpu_hog_changes_nothing_in_a_lockstep_mission() {
    // The mission's planner and perception run between frozen ticks of the simulator, so a
    // busy thread beside them changes when, on the wall clock, things happen, never what (one
    // is enough to show it, and each more lengthens the test on a 2-core CI machine).
    let (calm, mut loaded) = std::thread::scope(|s| {
        let loaded = s.spawn(|| mission_json(&["--fault", "cpu-hog:1"]));
        (mission_json(&[]), loaded.join().unwrap())
    });
    // A run given faults says which of the simulator's it took: none here.
    let taken = loaded["control"]
        .as_object_mut()
        .unwrap()
        .remove("faults_taken");
    assert_eq!(
        taken,
        Some(serde_json::json!({"knocks": 0, "hal_fault": false}))
    );
    assert_eq!(calm["success"], true, "{calm}");
    assert!(calm["pushes"].as_u64().unwrap() >= 1, "{calm}");
    assert_eq!(calm, loaded, "the hog changed the mission");
    assert_eq!(loaded["control"]["overruns"], 0);
}

/// When the one-box mission's first push is under way, simulated seconds (calibration and the
/// first looks take the time before it).
const FIRST_PUSH_AT_S: f64 = 100.0;

/// A camera that goes dark during the first push (`camera-dark`), the nodes as threads of this
/// process as `slp run` has them, but perception's frame timeout 2 s (`slp run` waits its peer
/// timeout, 30 s, for a frame): every request after the push is answered `NO_FRAME`; the planner
/// asks 3 times per look, the executor looks 3 times, then the mission stops with a fault, which
/// `slp run` exits with status 3. The control node never faults.
#[test]
fn a_camera_gone_dark_stops_the_mission_with_a_fault_after_three_asks_of_three_looks() {
    use slp::runtime::faults::FaultSpec;
    use slp::runtime::ipc::{Names, Shutdown};
    use slp::runtime::nodes::mission::{MissionOptions, run_mission};
    use slp::runtime::nodes::perception::run_sim_perception_with_faults;
    use slp::runtime::nodes::{NodeOptions, run_backend_control};
    use std::time::{Duration, Instant};

    let scenario = slp_sim::scenario::Scenario::resolve("one-box").unwrap();
    let instance = format!("dark{}", std::process::id());
    let names = Names::new(&instance).unwrap();
    let stop = Shutdown::new();
    let dark = vec![FaultSpec::CameraDark {
        at_s: FIRST_PUSH_AT_S,
    }];
    let control = {
        let opts = NodeOptions {
            instance: instance.clone(),
            freeze_when_settled: true,
            shutdown: stop.clone(),
            ..NodeOptions::default()
        };
        let s = scenario.clone();
        std::thread::spawn(move || run_backend_control(&s, &opts))
    };
    let perception = {
        let (s, n, st) = (scenario.clone(), names.clone(), stop.clone());
        std::thread::spawn(move || {
            let seeing = slp::runtime::nodes::perception::Seeing::of(
                &slp::runtime::config::StackConfig::default(),
                Duration::from_secs(2),
            );
            run_sim_perception_with_faults(&n, &st, &s, None, seeing, &dark, s.seed)
        })
    };
    let config = slp::runtime::config::StackConfig::default();
    let mission = run_mission(
        &scenario.lab(),
        &names,
        &stop,
        &MissionOptions {
            peer_timeout: Duration::from_secs(60),
            exec: config.exec_config(scenario.seed, slp_planner::EstimatorKind::Rls),
            config,
            progress: false,
            faults: Vec::new(),
        },
    );
    // The mission parks the arm and tells the control node to stop once it has settled.
    let t0 = Instant::now();
    while !control.is_finished() && t0.elapsed() < Duration::from_secs(120) {
        std::thread::sleep(Duration::from_millis(50));
    }
    stop.request();
    let (control, _) = control.join().unwrap().unwrap();
    let perceived = perception.join().unwrap().unwrap();
    let outcome = mission.unwrap();
    let exec = &outcome.exec;
    assert!(exec.pushes >= 1, "{:?}", exec.reason);
    match &exec.reason {
        slp_planner::StopReason::Fault { message } => assert!(
            message.contains("no observation after 3 looks")
                && message.contains("no camera frame arrived in time"),
            "{message}"
        ),
        other => panic!("the mission ended {other:?}"),
    }
    // Three looks of three requests each, every one answered NO_FRAME; all before them seen.
    assert_eq!(perceived.failures, 9, "{perceived:?}");
    assert!(perceived.observe > 9, "{perceived:?}");
    assert!(control.fault.is_none(), "{:?}", control.fault);
    let report = slp::runtime::run::build_report(
        slp::runtime::run::Site::World(&scenario),
        &control,
        &outcome,
        0.0,
        None,
    );
    assert_eq!(slp::cli::run::exit_code(&report), 3);
}

/// Three knocks 0.15 s apart during the one-box mission's second push (it is under way from
/// about 100 s of simulated time): the box ends some 45 mm and 34 degrees from the push's
/// prediction, beyond the executor's outlier gates (0.6 of the pusher's travel, 0.5 rad). One
/// knock (0.35 m/s and 1 rad/s) moves it about 20 mm and 15 degrees: within them, learned from.
const KNOCKS_IN_THE_SECOND_PUSH: [&str; 3] = ["knock:0@101.5", "knock:0@101.65", "knock:0@101.8"];

/// The `c` a progress line shows for box 0, as printed.
fn c_shown(line: &str) -> &str {
    line.split(" c ")
        .nth(1)
        .and_then(|r| r.split(" mm").next())
        .unwrap_or_else(|| panic!("no c in {line:?}"))
        .trim()
}

#[test]
fn a_knocked_outcome_far_off_its_push_is_not_learned_from_and_is_replanned() {
    let dir = std::env::temp_dir().join(format!("slp-knocked-{}", std::process::id()));
    let mut args = vec![
        "run",
        "--scenario",
        "one-box",
        "--report",
        dir.to_str().unwrap(),
    ];
    for k in KNOCKS_IN_THE_SECOND_PUSH {
        args.extend_from_slice(&["--fault", k]);
    }
    let o = slp(&args);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(0), "{err}");
    let file: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("report.json")).unwrap()).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    let (r, exec) = (&file["run"], &file["mission"]["exec"]);
    assert_eq!(r["success"], true, "{r}");
    assert_eq!(r["control"]["faults_taken"]["knocks"], 3, "{r}");
    // The knocked push: an outlier, not learned, replanned.
    let pushed: Vec<&str> = err
        .lines()
        .filter(|l| l.contains("slp run: push ") && l.contains(" of box 0: "))
        .collect();
    let knocked = pushed
        .iter()
        .position(|l| l.contains("push 2 of box 0:"))
        .unwrap_or_else(|| panic!("no second push:\n{err}"));
    assert!(
        pushed[knocked].contains("an outlier: not learned; off the plan: replan"),
        "{}",
        pushed[knocked]
    );
    assert_eq!(exec["history"][1]["replanned"], true);
    // What the model had learned from push 1 is what it had after push 2 ...
    assert_eq!(c_shown(pushed[knocked]), c_shown(pushed[knocked - 1]));
    // ... and every other push was learned from: one record per push but the knocked one,
    // numbered as the model counted them, and no record of the knocked push's error.
    let pushes = r["pushes"].as_u64().unwrap();
    assert!(pushes >= 3, "{pushes} pushes");
    let learning = exec["boxes"][0]["learning"].as_array().unwrap();
    assert_eq!(learning.len() as u64, pushes - 1, "{learning:?}");
    for (k, rec) in learning.iter().enumerate() {
        assert_eq!(rec["push"].as_u64(), Some(k as u64 + 1), "{rec}");
        assert!(rec["prediction_error_m"].as_f64().unwrap() < 0.03, "{rec}");
    }
}
