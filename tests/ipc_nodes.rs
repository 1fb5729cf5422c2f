//! The nodes over iceoryx2: `slp run`'s threads give `slp track`'s result; separate processes
//! give the same; the control loop keeps running and holds when the planner process is killed
//! mid-trajectory and its subscriber disappears; a SIGKILLed run leaves nothing that stops the
//! next from starting; peers that never come are reported, not waited on forever; a repeated
//! SIGTERM within a second is the same request (`timeout(1)` sends two), a later one kills.
//!
//! Child processes are this test binary re-invoked on the `child` test with `SLP_IPC_CHILD` set.
//! Every test uses its own instance name (process id and test name), so parallel tests never
//! share a service. The SIGKILL test's processes also run in a directory of their own whose
//! `config/iceoryx2.toml` (iceoryx2's project-local config, read first) gives them their own
//! root and prefix: the dead nodes' clean-up any node's start-up does is then theirs alone, so
//! what the kill left is there until the next run starts.
#![allow(clippy::unwrap_used)]

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use slp::runtime::ipc::messages::{
    AfterTrajectory, ControlCommandKind, ControlCommandMsg, ControlMode, ControlStatusMsg,
    JointStateMsg,
};
use slp::runtime::ipc::topics;
use slp::runtime::ipc::{IpcError, Names, Shutdown, create_node, open_topic};
use slp::runtime::nodes::{
    NodeError, NodeOptions, run_backend_control, run_planner_node, run_threads,
};
use slp::runtime::rig::RigOptions;
use slp::runtime::track::track;
use slp_sim::scenario::Scenario;

fn instance(test: &str) -> String {
    format!("t{}-{test}", std::process::id())
}

fn scenario() -> Scenario {
    Scenario::resolve("three-boxes").unwrap()
}

fn opts(test: &str) -> NodeOptions {
    NodeOptions {
        instance: instance(test),
        peer_timeout: Duration::from_secs(60),
        ..NodeOptions::default()
    }
}

/// The child side: runs the node named by `SLP_IPC_CHILD` on `SLP_IPC_INSTANCE`.
#[test]
fn child() {
    let Ok(which) = std::env::var("SLP_IPC_CHILD") else {
        return;
    };
    let mut o = NodeOptions {
        instance: std::env::var("SLP_IPC_INSTANCE").unwrap(),
        peer_timeout: Duration::from_secs(60),
        ..NodeOptions::default()
    };
    if std::env::var("SLP_IPC_THEN").as_deref() == Ok("hold") {
        o.after = AfterTrajectory::Hold;
    }
    let _ = slp::runtime::ipc::shutdown::install_signal_handlers();
    match which.as_str() {
        "signal-wait" => {
            // Waits for the stop, then does a little work after it (a report to write).
            println!("CHILD-READY");
            let stop = Shutdown::new();
            let t = Instant::now();
            while !stop.is_requested() && t.elapsed() < Duration::from_secs(60) {
                std::thread::sleep(Duration::from_millis(1));
            }
            std::thread::sleep(Duration::from_millis(200));
            println!(
                "CHILD-STOPPED {:?}",
                slp::runtime::ipc::shutdown::signal_received()
            );
        }
        "signal-hang" => {
            // A node that hangs: it never looks at the flag.
            println!("CHILD-READY");
            std::thread::sleep(Duration::from_secs(60));
            println!("CHILD-SURVIVED");
        }
        "planner" => match run_planner_node(&scenario(), &o) {
            Ok(out) => println!("CHILD-PLANNER {} {}", out.pushed_edge, out.done),
            Err(e) => println!("CHILD-PLANNER-ERR {e}"),
        },
        "control" => {
            let (r, _) = run_backend_control(&scenario(), &o).unwrap();
            println!("CHILD-CONTROL {}", serde_json::to_string(&r).unwrap());
        }
        "sigkill-check" => sigkill_check(&o),
        "hog" => {
            // Creates every control service as a control node would, then waits to be killed.
            let (r, _) = run_backend_control(&scenario(), &o).unwrap();
            println!("CHILD-HOG ended {}", r.trajectories_done);
        }
        other => panic!("unknown child {other}"),
    }
}

fn spawn_child(which: &str, instance: &str, then: &str) -> Child {
    Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "child", "--nocapture", "--test-threads=1"])
        .env("SLP_IPC_CHILD", which)
        .env("SLP_IPC_INSTANCE", instance)
        .env("SLP_IPC_THEN", then)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap()
}

#[test]
fn threads_give_the_result_of_track() {
    let s = scenario();
    let (tracked, _) = track(&s, &RigOptions::default()).unwrap();
    let (ran, summary) = run_threads(&s, &opts("threads")).unwrap();
    assert!(summary.fault.is_none());
    assert_eq!(summary.trajectories_done, 1);
    assert_eq!(ran.pushed_edge, tracked.pushed_edge);
    assert_eq!(ran.pacing, "lockstep");
    // The nodes plan and check from the measured joints, which the simulator (f32 inside) gives
    // back 5e-8 rad off the commanded start that `slp track` uses. The box follows that start
    // closely (measured in release: 0.8 um and 2.9e-5 rad apart with the simulator's default
    // `tilt_inertia_scale`; under 1e-5 rad with the solid box's inertia); the tolerances, 5 um
    // and 1e-4 rad, leave room above that.
    let close = |a: f64, b: f64, tol: f64| (a - b).abs() <= tol;
    let some = |v: Option<f64>| v.expect("the simulator reports the box");
    assert!(close(
        some(ran.box_displacement_m),
        some(tracked.box_displacement_m),
        5e-6
    ));
    assert!(close(
        some(ran.box_rotation_rad),
        some(tracked.box_rotation_rad),
        1e-4
    ));
    assert!(close(
        ran.max_tracking_error_m,
        tracked.max_tracking_error_m,
        1e-6
    ));
    assert!(close(
        ran.min_pusher_height_m,
        tracked.min_pusher_height_m,
        1e-6
    ));
    assert!(close(ran.time_scale, tracked.time_scale, 1e-9));
    assert!(close(ran.sim_time_s, tracked.sim_time_s, 0.0105));
}

fn child_output(child: Child) -> (bool, String) {
    let out = child.wait_with_output().unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
    )
}

fn control_report(stdout: &str) -> serde_json::Value {
    let line = stdout
        .lines()
        .find_map(|l| l.split_once("CHILD-CONTROL ").map(|(_, r)| r))
        .unwrap_or_else(|| panic!("no control report in {stdout:?}"));
    serde_json::from_str(line).unwrap()
}

#[test]
fn processes_give_the_result_of_track() {
    let inst = instance("procs");
    // The planner first: it waits for the control node.
    let planner = spawn_child("planner", &inst, "stop");
    let control = spawn_child("control", &inst, "stop");
    let (ok_c, out_c) = child_output(control);
    let (ok_p, out_p) = child_output(planner);
    assert!(ok_c && ok_p, "control: {out_c}\nplanner: {out_p}");
    let (tracked, _) = track(&scenario(), &RigOptions::default()).unwrap();
    assert!(out_p.contains(&format!("CHILD-PLANNER {} true", tracked.pushed_edge)));
    let r = control_report(&out_c);
    assert_eq!(r["trajectories_done"], 1);
    assert!(r["fault"].is_null());
    let f = |k: &str| r[k].as_f64().unwrap();
    assert!((f("box_displacement_m") - tracked.box_displacement_m.unwrap()).abs() <= 1e-6);
    assert!((f("max_tracking_error_m") - tracked.max_tracking_error_m).abs() <= 1e-6);
    assert!((f("min_pusher_height_m") - tracked.min_pusher_height_m).abs() <= 1e-6);
}

/// A subscriber of the control status, as a test's eyes.
struct Watch {
    _node: iceoryx2::node::Node<slp::runtime::ipc::Svc>,
    status: iceoryx2::port::subscriber::Subscriber<slp::runtime::ipc::Svc, ControlStatusMsg, ()>,
    joints: iceoryx2::port::subscriber::Subscriber<slp::runtime::ipc::Svc, JointStateMsg, ()>,
    commands: iceoryx2::port::publisher::Publisher<slp::runtime::ipc::Svc, ControlCommandMsg, ()>,
    newest: ControlStatusMsg,
    newest_joints: JointStateMsg,
}

impl Watch {
    fn new(inst: &str) -> Self {
        let names = Names::new(inst).unwrap();
        let node = create_node(&names, "watch").unwrap();
        let status = open_topic::<ControlStatusMsg>(&node, &names, topics::CONTROL_STATUS)
            .unwrap()
            .subscriber_builder()
            .create()
            .unwrap();
        let joints = open_topic::<JointStateMsg>(&node, &names, topics::JOINT_STATE)
            .unwrap()
            .subscriber_builder()
            .create()
            .unwrap();
        let commands = open_topic::<ControlCommandMsg>(&node, &names, topics::CONTROL_COMMAND)
            .unwrap()
            .publisher_builder()
            .create()
            .unwrap();
        Self {
            _node: node,
            status,
            joints,
            commands,
            newest: ControlStatusMsg::default(),
            newest_joints: JointStateMsg::default(),
        }
    }

    fn update(&mut self) {
        while let Some(s) = self.status.receive().unwrap() {
            self.newest = *s.payload();
        }
        while let Some(s) = self.joints.receive().unwrap() {
            self.newest_joints = *s.payload();
        }
    }

    fn wait_for(&mut self, what: &str, mut cond: impl FnMut(&ControlStatusMsg) -> bool) {
        let start = Instant::now();
        loop {
            self.update();
            if cond(&self.newest) {
                return;
            }
            assert!(
                start.elapsed() < Duration::from_secs(120),
                "timed out waiting for {what}; last status {:?}",
                self.newest
            );
            std::thread::sleep(Duration::from_millis(1));
        }
    }
}

fn kill(child: &Child, sig: i32) {
    let pid = i32::try_from(child.id()).unwrap();
    // SAFETY: kill(2) on our own child's pid.
    assert_eq!(unsafe { libc::kill(pid, sig) }, 0);
}

/// Spawns a signal child and waits until it has installed its handlers.
fn ready_child(
    which: &str,
) -> (
    Child,
    std::io::Lines<std::io::BufReader<std::process::ChildStdout>>,
) {
    use std::io::BufRead;
    let mut child = spawn_child(which, &instance(which), "");
    let mut lines = std::io::BufReader::new(child.stdout.take().unwrap()).lines();
    while let Some(line) = lines.next() {
        if line.unwrap().contains("CHILD-READY") {
            return (child, lines);
        }
    }
    let status = child.wait();
    panic!("the child ended before it was ready: {status:?}");
}

/// `timeout(1)` sends its TERM to the child and then to the child's process group: two TERMs,
/// the second after the first was delivered. The second is the same request, not a kill.
#[test]
fn a_second_sigterm_soon_after_the_first_does_not_kill() {
    let (mut child, lines) = ready_child("signal-wait");
    kill(&child, libc::SIGTERM);
    std::thread::sleep(Duration::from_millis(20));
    kill(&child, libc::SIGTERM);
    let status = child.wait().unwrap();
    let out: Vec<String> = lines.map(Result::unwrap).collect();
    assert!(status.success(), "{status:?} {out:?}");
    assert!(
        out.iter().any(|l| l.contains("CHILD-STOPPED Some(15)")),
        "{out:?}"
    );
}

/// SIGINT (Ctrl-C) is the same request as SIGTERM: the process stops in order and says which
/// signal asked.
#[test]
fn a_sigint_stops_a_process_as_a_sigterm_does() {
    let (mut child, lines) = ready_child("signal-wait");
    kill(&child, libc::SIGINT);
    let status = child.wait().unwrap();
    let out: Vec<String> = lines.map(Result::unwrap).collect();
    assert!(status.success(), "{status:?} {out:?}");
    assert!(
        out.iter().any(|l| l.contains("CHILD-STOPPED Some(2)")),
        "{out:?}"
    );
}

/// A process that does not stop on the first signal is killed by one that comes a second or
/// more later (and not sooner).
#[test]
fn a_later_sigterm_kills_a_process_that_hangs() {
    use std::os::unix::process::ExitStatusExt;
    let (mut child, lines) = ready_child("signal-hang");
    let first = Instant::now();
    kill(&child, libc::SIGTERM);
    let status = loop {
        std::thread::sleep(Duration::from_millis(250));
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if first.elapsed() > Duration::from_secs(30) {
            let _ = child.kill();
            panic!("repeated TERMs for 30 s did not kill the child");
        }
        kill(&child, libc::SIGTERM);
    };
    let after = first.elapsed();
    let out: Vec<String> = lines.map(Result::unwrap).collect();
    assert_eq!(status.signal(), Some(libc::SIGTERM), "{status:?} {out:?}");
    // The child's own clock decides; ours started before its first signal.
    assert!(after >= Duration::from_secs(1), "killed after {after:?}");
}

/// Regression guard for the safety case: the planner process is killed mid-trajectory
/// (its subscribers vanish with it); the control loop keeps ticking, finishes the checked
/// trajectory and holds position until told to stop.
#[test]
fn control_keeps_running_and_holds_when_the_planner_is_killed() {
    let o = NodeOptions {
        after: AfterTrajectory::Hold,
        ..opts("killplanner")
    };
    let control_opts = o.clone();
    let control = std::thread::spawn(move || run_backend_control(&scenario(), &control_opts));
    let mut planner = spawn_child("planner", &o.instance, "hold");
    let mut watch = Watch::new(&o.instance);
    watch.wait_for("the push to start", |s| {
        s.last_started_seq == 1 && s.control_mode() == ControlMode::Tracking
    });
    kill(&planner, libc::SIGKILL);
    let _ = planner.wait();
    let killed_at = watch.newest.tick;
    assert!(
        !watch.newest.is_done(1),
        "killed after the trajectory ended"
    );
    watch.wait_for("the trajectory to finish", |s| s.is_done(1));
    let done_at = watch.newest.tick;
    // Keep watching for two seconds of loop time: still ticking, holding, no fault.
    watch.wait_for("two more seconds of holding", |s| s.tick > done_at + 2_000);
    assert_eq!(watch.newest.control_mode(), ControlMode::Holding);
    assert_eq!(watch.newest.fault_kind, 0);
    let speed = watch
        .newest_joints
        .qd_rad_s
        .iter()
        .fold(0.0f64, |m, v| m.max(v.abs()));
    assert!(speed < 1e-3, "the arm moves at {speed} rad/s while holding");
    assert!(watch.newest.tick > killed_at);
    assert!(
        watch
            .commands
            .send_copy(ControlCommandMsg::new(1, ControlCommandKind::Stop))
            .is_ok()
    );
    let (report, summary) = control.join().unwrap().unwrap();
    assert!(summary.fault.is_none());
    assert_eq!(report.trajectories_done, 1);
    assert_eq!(summary.trajectories_rejected, 0);
}

/// The SIGKILL test's checker, in a child process with an iceoryx2 root of its own: a control
/// and a planner process killed mid-push; the dead nodes they leave counted; the next run on
/// the same services; the dead nodes counted again.
fn sigkill_check(o: &NodeOptions) {
    let inst = o.instance.as_str();
    let global = &iceoryx2::config::Config::global_config().global;
    println!("CHILD-IOX2 {} {}", global.root_path(), global.prefix);
    let control = spawn_child("control", inst, "stop");
    let planner = spawn_child("planner", inst, "stop");
    let mut watch = Watch::new(inst);
    watch.wait_for("the push to start", |s| s.last_started_seq == 1);
    for mut c in [control, planner] {
        kill(&c, libc::SIGKILL);
        let _ = c.wait();
    }
    let names = Names::new(inst).unwrap();
    println!(
        "CHILD-DEAD-AFTER-KILL {}",
        slp::runtime::ipc::dead_nodes(&names).unwrap()
    );
    drop(watch);
    let (report, summary) = run_threads(&scenario(), o).unwrap();
    println!(
        "CHILD-NEXT-RUN {} {} {}",
        summary.trajectories_done,
        summary.fault.is_none(),
        report.box_displacement_m.unwrap_or(0.0)
    );
    println!(
        "CHILD-DEAD-AFTER-NEXT {}",
        slp::runtime::ipc::dead_nodes(&names).unwrap()
    );
}

#[test]
fn a_killed_run_leaves_nothing_that_stops_the_next() {
    // An iceoryx2 root and prefix of this test's own (see the module's comment).
    let dir = std::env::temp_dir().join(format!("slp-sigkill-{}", std::process::id()));
    let root = dir.join("iox2");
    std::fs::create_dir_all(dir.join("config")).unwrap();
    std::fs::create_dir_all(&root).unwrap();
    std::fs::write(
        dir.join("config/iceoryx2.toml"),
        format!(
            "[global]\nroot-path = \"{}/\"\nprefix = \"slpk{}_\"\n",
            root.display(),
            std::process::id()
        ),
    )
    .unwrap();
    let inst = instance("sigkill");
    let out = Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "child", "--nocapture", "--test-threads=1"])
        .current_dir(&dir)
        .env("SLP_IPC_CHILD", "sigkill-check")
        .env("SLP_IPC_INSTANCE", &inst)
        .stderr(Stdio::inherit())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let _ = std::fs::remove_dir_all(&dir);
    // iceoryx2 keeps one management segment per prefix in /dev/shm: this test's is its own.
    let prefix = format!("slpk{}_", std::process::id());
    for e in std::fs::read_dir("/dev/shm")
        .into_iter()
        .flatten()
        .flatten()
    {
        if e.file_name().to_string_lossy().starts_with(&prefix) {
            let _ = std::fs::remove_file(e.path());
        }
    }
    assert!(out.status.success(), "{stdout}");
    let field = |tag: &str| -> Vec<String> {
        stdout
            .lines()
            .find_map(|l| l.split_once(tag).map(|(_, r)| r.to_owned()))
            .unwrap_or_else(|| panic!("no {tag:?} in {stdout:?}"))
            .split_whitespace()
            .map(str::to_owned)
            .collect()
    };
    // The checker ran on this test's own iceoryx2 root and prefix.
    assert_eq!(
        field("CHILD-IOX2 "),
        [
            format!("{}/", root.display()),
            format!("slpk{}_", std::process::id())
        ],
        "{stdout}"
    );
    // The killed nodes left their shared memory behind ...
    let dead: usize = field("CHILD-DEAD-AFTER-KILL ")[0].parse().unwrap();
    assert!(dead > 0, "the kill left no dead node: {stdout}");
    // ... the next run on the same services starts and finishes cleanly ...
    let next = field("CHILD-NEXT-RUN ");
    assert_eq!(next[0], "1", "{stdout}");
    assert_eq!(next[1], "true", "{stdout}");
    assert!(next[2].parse::<f64>().unwrap() > 0.01, "{stdout}");
    // ... and its start-up removed what the killed nodes left.
    assert_eq!(field("CHILD-DEAD-AFTER-NEXT ")[0], "0", "{stdout}");
}

#[test]
fn sigterm_stops_the_nodes_and_the_arm() {
    let inst = instance("sigterm");
    let control = spawn_child("control", &inst, "hold");
    let planner = spawn_child("planner", &inst, "hold");
    let mut watch = Watch::new(&inst);
    watch.wait_for("the push to start", |s| s.last_started_seq == 1);
    kill(&control, libc::SIGTERM);
    kill(&planner, libc::SIGTERM);
    let (ok_c, out_c) = child_output(control);
    let (_, out_p) = child_output(planner);
    assert!(ok_c, "control did not end cleanly: {out_c}");
    let r = control_report(&out_c);
    assert!(r["fault"].is_null(), "{r}");
    watch.wait_for("the final status", |s| {
        s.control_mode() == ControlMode::Stopped
    });
    assert!(out_p.contains("CHILD-PLANNER +x false"), "{out_p}");
}

#[test]
fn missing_peers_are_reported_not_awaited_forever() {
    let o = NodeOptions {
        peer_timeout: Duration::from_millis(300),
        ..opts("nopeer")
    };
    match run_planner_node(&scenario(), &o) {
        Err(NodeError::Ipc(IpcError::PeerTimeout { what, .. })) => {
            assert!(what.contains("joint_state"), "{what}");
        }
        other => panic!("expected a peer timeout, got {other:?}"),
    }
    let o = NodeOptions {
        peer_timeout: Duration::from_millis(300),
        ..opts("nopeer2")
    };
    match run_backend_control(&scenario(), &o) {
        Err(NodeError::Ipc(IpcError::PeerTimeout { what, .. })) => {
            assert!(what.contains("trajectory"), "{what}");
        }
        other => panic!("expected a peer timeout, got {:?}", other.map(|r| r.0)),
    }
    let stop = Shutdown::new();
    stop.request();
    let o = NodeOptions {
        shutdown: stop,
        ..opts("nopeer3")
    };
    assert!(matches!(
        run_planner_node(&scenario(), &o),
        Err(NodeError::Ipc(IpcError::ShutDown { .. }))
    ));
}

/// The same push paced by the wall clock at 1 kHz (13 s): the io thread checks the trajectory
/// while the loop already holds.
#[test]
fn realtime_threads_run() {
    let mut o = opts("realtime");
    o.rig.realtime = true;
    o.rig.request_rt = false;
    let (r, summary) = run_threads(&scenario(), &o).unwrap();
    assert_eq!(summary.trajectories_done, 1);
    assert!(summary.fault.is_none());
    assert_eq!(r.pacing, "realtime");
    println!("{}", serde_json::to_string_pretty(&r).unwrap());
}
