//! Nodes killed and restarted mid-mission rejoin, as separate processes of the real binary:
//! the perception node is SIGKILLed after the calibration and started again (a request that
//! died with it is asked once more after the planner's peer timeout; the new node answers
//! uncalibrated, the planner calibrates again and goes on); then the planner is SIGKILLed and
//! started again (the control node holds meanwhile; the new planner calibrates and finishes the
//! mission). The control node runs throughout and never faults. A perception node killed and
//! never started again stops the mission at the planner's second peer timeout; with none at all
//! the planner stops before the arm moves; the control node holds the arm in both.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

struct Node {
    child: Child,
    log: PathBuf,
}

fn start(dir: &Path, name: &str, args: &[&str]) -> Node {
    let log = dir.join(format!("{name}.log"));
    let file = std::fs::File::create(&log).unwrap();
    let child = Command::new(env!("CARGO_BIN_EXE_slp"))
        .arg("node")
        .args(args)
        .stdout(Stdio::null())
        .stderr(file)
        .spawn()
        .expect("slp node starts");
    Node { child, log }
}

fn log_of(n: &Node) -> String {
    std::fs::read_to_string(&n.log).unwrap_or_default()
}

/// Waits until the node's log contains `line` (or the node ends, or 10 minutes pass).
fn wait_for(n: &mut Node, line: &str) {
    let t0 = Instant::now();
    while !log_of(n).contains(line) {
        assert!(
            t0.elapsed() < Duration::from_secs(600),
            "no {line:?} after 10 min:\n{}",
            log_of(n)
        );
        if let Ok(Some(status)) = n.child.try_wait() {
            panic!("ended ({status}) before {line:?}:\n{}", log_of(n));
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn sigkill(n: &mut Node) {
    let pid = i32::try_from(n.child.id()).unwrap();
    // SAFETY: kill(2) on our own child's pid.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGKILL) }, 0);
    let _ = n.child.wait();
}

#[test]
fn killed_perception_and_planner_nodes_rejoin_and_the_mission_succeeds() {
    let dir = std::env::temp_dir().join(format!("slp-restart-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let inst = format!("restart{}", std::process::id());
    let common = ["--instance", inst.as_str(), "--scenario", "one-box"];
    let with = |extra: &[&'static str]| -> Vec<&str> {
        let mut v: Vec<&str> = Vec::new();
        v.extend_from_slice(&extra[..1]);
        v.extend_from_slice(&common);
        v.extend_from_slice(&extra[1..]);
        v
    };
    let mut control = start(
        &dir,
        "control",
        &with(&["control", "--freeze-when-settled"]),
    );
    let mut perception = start(&dir, "perception-1", &with(&["perception"]));
    let planner_args = with(&["planner", "--mission", "--peer-timeout-s", "5"]);
    let mut planner = start(&dir, "planner-1", &planner_args);

    // Perception dies after the calibration, while the planner is about to ask it to observe.
    wait_for(&mut planner, "camera calibrated from");
    sigkill(&mut perception);
    let mut perception = start(&dir, "perception-2", &with(&["perception"]));
    wait_for(&mut planner, "calibrating again");
    wait_for(&mut planner, "camera calibrated again");
    // (Whether the planner's observe request died with the old node, and was asked once more
    // after the peer timeout, or was sent to the new one, depends on where the kill landed;
    // either way the new node answers uncalibrated and the planner calibrates it again.)

    // Then the planner dies; the control node holds the arm until a new planner takes over.
    wait_for(&mut planner, "slp run: push   1/");
    sigkill(&mut planner);
    std::thread::sleep(Duration::from_millis(500));
    assert!(
        control.child.try_wait().unwrap().is_none(),
        "the control node ended with the planner:\n{}",
        log_of(&control)
    );
    let mut planner = start(&dir, "planner-2", &planner_args);
    let status = loop {
        if let Some(s) = planner.child.try_wait().unwrap() {
            break s;
        }
        std::thread::sleep(Duration::from_millis(200));
    };
    let second = log_of(&planner);
    assert!(
        status.success(),
        "the new planner failed ({status}):\n{second}"
    );
    assert!(second.contains("mission succeeded"), "{second}");

    // The control node stops with the new planner's last trajectory, with no fault.
    let t0 = Instant::now();
    let cstatus = loop {
        if let Some(s) = control.child.try_wait().unwrap() {
            break s;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(120),
            "control did not stop"
        );
        std::thread::sleep(Duration::from_millis(200));
    };
    let clog = log_of(&control);
    assert!(cstatus.success(), "control ended with {cstatus}:\n{clog}");
    assert!(clog.contains("the arm is deactivated"), "{clog}");
    assert!(
        !clog.contains("fault") && !clog.contains("halted"),
        "{clog}"
    );
    assert!(clog.contains("the planner left"), "{clog}");
    sigkill(&mut perception);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Waits for the node to end, at most 10 minutes.
fn wait_end(n: &mut Node) -> std::process::ExitStatus {
    let t0 = Instant::now();
    loop {
        if let Some(s) = n.child.try_wait().unwrap() {
            return s;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(600),
            "did not end:\n{}",
            log_of(n)
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// SIGTERM, then the exit status.
fn sigterm(n: &mut Node) -> std::process::ExitStatus {
    let pid = i32::try_from(n.child.id()).unwrap();
    // SAFETY: kill(2) on our own child's pid.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGTERM) }, 0);
    wait_end(n)
}

/// The control node is still running, holding, and has neither faulted nor halted; a SIGTERM
/// then stops it cleanly.
fn control_held_and_stops_cleanly(control: &mut Node) {
    std::thread::sleep(Duration::from_millis(500));
    assert!(
        control.child.try_wait().unwrap().is_none(),
        "the control node ended with the planner:\n{}",
        log_of(control)
    );
    let status = sigterm(control);
    let clog = log_of(control);
    assert!(
        !clog.contains("fault") && !clog.contains("halted"),
        "{clog}"
    );
    assert!(clog.contains("the arm is deactivated"), "{clog}");
    // Stopped in order by the SIGTERM, not killed by it: 128 + 15.
    assert_eq!(
        status.code(),
        Some(143),
        "control not stopped in order: {status}\n{clog}"
    );
}

/// A perception node killed after the calibration and never started again: the planner's
/// next request goes unanswered, is asked once more after the peer timeout (3 s here), and
/// the second timeout stops the mission with a fault (exit 3); the control node holds the arm
/// throughout and never faults.
#[test]
fn a_perception_node_gone_for_good_stops_the_mission_at_the_second_timeout_and_the_arm_holds() {
    let dir = std::env::temp_dir().join(format!("slp-noperc-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let inst = format!("noperc{}", std::process::id());
    let common = ["--instance", inst.as_str(), "--scenario", "one-box"];
    let args = |node: &'static str, extra: &[&'static str]| -> Vec<&str> {
        let mut v = vec![node];
        v.extend_from_slice(&common);
        v.extend_from_slice(extra);
        v
    };
    let mut control = start(
        &dir,
        "control",
        &args("control", &["--freeze-when-settled"]),
    );
    let mut perception = start(&dir, "perception", &args("perception", &[]));
    let mut planner = start(
        &dir,
        "planner",
        &args("planner", &["--mission", "--peer-timeout-s", "3"]),
    );
    wait_for(&mut planner, "camera calibrated from");
    sigkill(&mut perception);
    let status = wait_end(&mut planner);
    let plog = log_of(&planner);
    assert_eq!(status.code(), Some(3), "{status}:\n{plog}");
    assert!(
        plog.contains("within 3 s: asking once more"),
        "no second request:\n{plog}"
    );
    assert!(plog.contains("within 3 s, twice"), "{plog}");
    control_held_and_stops_cleanly(&mut control);
    let _ = std::fs::remove_dir_all(&dir);
}

/// No perception node at all: the planner waits its peer timeout for perception's request
/// subscriber, then stops (exit 3) before it moves the arm; the control node, which never got
/// a trajectory, holds the arm where it started.
#[test]
fn without_a_perception_node_the_planner_stops_before_the_arm_moves() {
    let dir = std::env::temp_dir().join(format!("slp-noperc0-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let inst = format!("noperc0{}", std::process::id());
    let common = ["--instance", inst.as_str(), "--scenario", "one-box"];
    let mut c = vec!["control"];
    c.extend_from_slice(&common);
    c.push("--freeze-when-settled");
    let mut control = start(&dir, "control", &c);
    let mut p = vec!["planner"];
    p.extend_from_slice(&common);
    p.extend_from_slice(&["--mission", "--peer-timeout-s", "2"]);
    let mut planner = start(&dir, "planner", &p);
    let status = wait_end(&mut planner);
    let plog = log_of(&planner);
    assert_eq!(status.code(), Some(3), "{status}:\n{plog}");
    assert!(
        plog.contains("the perception node's request subscriber"),
        "{plog}"
    );
    assert!(
        !plog.contains("calibrat"),
        "the planner moved the arm:\n{plog}"
    );
    // The control node is still waiting for a first trajectory: the arm never moved.
    assert!(
        control.child.try_wait().unwrap().is_none(),
        "{}",
        log_of(&control)
    );
    let _ = sigterm(&mut control);
    let clog = log_of(&control);
    assert!(
        !clog.contains("fault") && !clog.contains("halted"),
        "{clog}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
