//! The command line: bad input gets a clear message and exit status 2; good input works.
#![allow(clippy::unwrap_used)]

#[path = "common/bin.rs"]
mod bin;
use bin::{slp, stderr, temp_file};

#[test]
fn scenarios_lists_the_builtins() {
    let o = slp(&["scenarios"]);
    assert!(o.status.success());
    let out = String::from_utf8_lossy(&o.stdout);
    for name in ["three-boxes", "one-box"] {
        assert!(out.contains(name), "{out}");
    }
}

#[test]
fn check_accepts_a_valid_file() {
    let p = temp_file(
        "ok.toml",
        "[table]\ncenter = [0.45, 0.0]\nsize = [0.5, 0.7]\n[[box]]\nsize = [0.1, 0.06, 0.05]\n\
         mass = 0.4\nfriction = 0.35\nstart = [0.45, 0.0, 0.0]\ngoal = [0.55, 0.05, 0.3]\n",
    );
    let o = slp(&["check", p.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn check_names_field_and_line_of_a_bad_value() {
    let p = temp_file(
        "bad.toml",
        "[table]\ncenter = [0.45, 0.0]\nsize = [0.5, 0.7]\n[[box]]\nsize = [0.1, 0.06, 0.05]\n\
         mass = -0.4\nfriction = 0.35\nstart = [0.45, 0.0, 0.0]\ngoal = [0.55, 0.05, 0.3]\n",
    );
    let o = slp(&["check", p.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let e = stderr(&o);
    assert!(e.contains("box[0].mass"), "{e}");
    assert!(e.contains("line 6"), "{e}");
}

#[test]
fn check_rejects_garbage_and_missing_files() {
    let p = temp_file("garbage.toml", "\u{0}\u{1}not toml at all [[[");
    let o = slp(&["check", p.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("line 1"), "{}", stderr(&o));
    let o = slp(&["check", "/nonexistent/slp/scenario.toml"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("/nonexistent/slp/scenario.toml"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn unknown_scenario_name_is_bad_input() {
    let o = slp(&["track", "--scenario", "no-such-scenario", "--json"]);
    assert_eq!(o.status.code(), Some(2));
    let e = stderr(&o);
    assert!(
        e.contains("no-such-scenario") && e.contains("three-boxes"),
        "{e}"
    );
    assert!(o.stdout.is_empty(), "nothing on stdout on bad input");
}

#[test]
fn bad_flags_are_bad_input() {
    for args in [
        &["track", "--seed", "minus-one"][..],
        &["track", "--no-such-flag"][..],
        &["fly"][..],
        &["check"][..],
    ] {
        let o = slp(args);
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        assert!(!stderr(&o).is_empty(), "{args:?}: no message");
    }
}

/// The mission needs a camera: on the LWA3 driver only the simulated lab has one, and the
/// simulated lab steps its physics by the bus clock, so it refuses real-time pacing. Both are
/// refused before any node starts.
#[test]
fn a_mission_on_an_arm_without_a_camera_or_a_realtime_simulated_lab_is_bad_input() {
    for (args, says) in [
        (
            &["run", "--backend", "lwa3", "--no-report"][..],
            "--can sim-lab",
        ),
        (
            &[
                "run",
                "--backend",
                "lwa3",
                "--can",
                "sim-lab",
                "--realtime",
                "--no-report",
            ][..],
            "lockstep only",
        ),
        (
            &[
                "track",
                "--backend",
                "lwa3",
                "--can",
                "sim-lab",
                "--realtime",
            ][..],
            "lockstep only",
        ),
    ] {
        let o = slp(args);
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        let e = stderr(&o);
        assert!(e.contains(says), "{args:?}: {e}");
        assert!(
            !e.contains("slp perception: up"),
            "{args:?} started nodes: {e}"
        );
    }
}

/// A lab file (`slp check --lab`, `slp run --lab`, `slp node planner|perception --lab`): a
/// scenario file whose boxes may leave out start, mass and friction, held to every other rule.
#[test]
fn a_lab_file_is_checked_and_bad_ones_are_bad_input_naming_the_line() {
    let lab = concat!(env!("CARGO_MANIFEST_DIR"), "/docs/lab/three-boxes.toml");
    let o = slp(&["check", "--lab", lab]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("lab file, 3 box(es), 0 with a start"), "{out}");
    // Not a scenario file: the simulator would need each box's mass.
    let o = slp(&["check", lab]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("missing required key `box[0].mass`"),
        "{}",
        stderr(&o)
    );

    let off_table = temp_file(
        "lab-off-table.toml",
        "[table]\ncenter = [0.45, 0.0]\nsize = [0.5, 0.7]\n[[box]]\nsize = [0.1, 0.06, 0.05]\n\
         goal = [0.95, 0.05, 0.3]\n",
    );
    let garbage = temp_file("lab-garbage.toml", "[[box]]\nsize = \"big\"\n");
    let missing = "/nonexistent/slp/lab.toml";
    for (args, says) in [
        (
            vec!["check", "--lab", off_table.to_str().unwrap()],
            "line 6",
        ),
        (vec!["check", "--lab", garbage.to_str().unwrap()], "line 2"),
        (
            vec!["run", "--lab", off_table.to_str().unwrap(), "--no-report"],
            "--lab: ",
        ),
        (vec!["run", "--lab", missing, "--no-report"], missing),
        (
            vec!["node", "perception", "--lab", garbage.to_str().unwrap()],
            "box[0].size",
        ),
        (
            vec!["node", "planner", "--mission", "--lab", missing],
            missing,
        ),
        (vec!["node", "planner", "--lab", lab], "--mission"),
        (vec!["run", "--scripted", "--lab", lab], "--scripted"),
        // On the arm the lab file is the table and the camera a device; in a simulated world
        // the camera is the simulator's.
        (
            vec![
                "run",
                "--backend",
                "lwa3",
                "--can",
                "can7",
                "--camera",
                "/dev/video9",
            ],
            "needs a lab file",
        ),
        (
            vec!["run", "--backend", "lwa3", "--can", "can7", "--lab", lab],
            "--camera /dev/videoN",
        ),
        (
            vec!["run", "--camera", "/dev/video9", "--no-report"],
            "in-process simulated lab render their own",
        ),
        (
            vec!["run", "--scripted", "--camera", "/dev/video9"],
            "--scripted",
        ),
    ] {
        let o = slp(&args);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {e}");
        assert!(e.contains(says), "{args:?}: {e}");
        assert!(o.stdout.is_empty(), "{args:?}: nothing on stdout");
    }
}

/// The mission on the arm: without the `v4l2` feature `--camera` is refused before anything
/// starts, saying how to build it; with it, a CAN interface that does not exist fails the run
/// (exit 3) naming the interface, before the camera is opened.
#[test]
fn the_mission_on_an_arm_needs_a_v4l2_build_and_an_interface_that_exists() {
    let lab = concat!(env!("CARGO_MANIFEST_DIR"), "/docs/lab/three-boxes.toml");
    let args = [
        "run",
        "--backend",
        "lwa3",
        "--can",
        "slpnocan0",
        "--camera",
        "/dev/video9",
        "--lab",
        lab,
        "--no-report",
    ];
    let o = slp(&args);
    let e = stderr(&o);
    if cfg!(feature = "v4l2") {
        assert_eq!(o.status.code(), Some(3), "{e}");
        assert!(e.contains("CAN interface slpnocan0"), "{e}");
    } else {
        assert_eq!(o.status.code(), Some(2), "{e}");
        assert!(
            e.contains("built without V4L2 support") && e.contains("--features v4l2"),
            "{e}"
        );
    }
}

/// `--camera sim-lab` needs no V4L2 build: beside a CAN interface that does not exist, the
/// mission fails on the interface (a fault: exit 3), having refused nothing about the camera.
#[test]
fn the_mission_beside_a_served_lab_reads_its_camera_without_a_v4l2_build() {
    let lab = concat!(env!("CARGO_MANIFEST_DIR"), "/docs/lab/one-box.toml");
    let o = slp(&[
        "run",
        "--backend",
        "lwa3",
        "--can",
        "slpnocan0",
        "--camera",
        "sim-lab",
        "--lab",
        lab,
        "--no-report",
    ]);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(3), "{e}");
    assert!(e.contains("CAN interface slpnocan0"), "{e}");
    assert!(!e.contains("V4L2"), "{e}");
}

/// `slp sim serve`'s bad flags and interfaces are bad input, each with its reason.
#[test]
fn slp_sim_serve_refuses_bad_flags_with_their_reason() {
    for (args, says) in [
        (&["sim", "serve"][..], "--can"),
        (&["sim", "serve", "--can", "sim-lab"][..], "in-process bus"),
        (&["sim", "serve", "--can", "emulated"][..], "in-process bus"),
        (
            &["sim", "serve", "--can", "vcan0", "--fps", "0"][..],
            "--fps 0",
        ),
        (
            &["sim", "serve", "--can", "vcan0", "--fps", "nan"][..],
            "--fps NaN",
        ),
        (
            &["sim", "serve", "--can", "vcan0", "--seconds=-1"][..],
            "--seconds -1",
        ),
        (
            &["sim", "serve", "--can", "vcan0", "--watchdog-ms", "0"][..],
            "--watchdog-ms 0",
        ),
        (
            &[
                "sim",
                "serve",
                "--can",
                "vcan0",
                "--scenario",
                "no-such-table",
            ][..],
            "no-such-table",
        ),
        (
            &[
                "sim",
                "serve",
                "--can",
                "vcan0",
                "--motors",
                "/nonexistent.toml",
            ][..],
            "/nonexistent.toml",
        ),
        (
            &["sim", "serve", "--can", "slpnocan0"][..],
            "CAN interface slpnocan0",
        ),
        (
            &[
                "run",
                "--backend",
                "lwa3",
                "--can",
                "slpnocan0",
                "--camera",
                "sim-lab:",
            ][..],
            "--instance",
        ),
        (
            &["sim", "serve", "--can", "vcan0", "--time-scale", "2"][..],
            "--time-scale 2",
        ),
        (
            &["run", "--time-scale", "0.5", "--no-report"][..],
            "only for the LWA3",
        ),
        (
            &[
                "run",
                "--backend",
                "lwa3",
                "--can",
                "sim-lab",
                "--time-scale",
                "0.5",
                "--no-report",
            ][..],
            "only for the LWA3",
        ),
        (
            &[
                "run",
                "--backend",
                "lwa3",
                "--can",
                "vcan0",
                "--time-scale",
                "0",
                "--no-report",
            ][..],
            "--time-scale 0",
        ),
    ] {
        let o = slp(args);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {e}");
        assert!(e.contains(says), "{args:?}: {e}");
    }
}

/// Diagnostics go through one filter: the nodes' lines at info by default, none with -q (the
/// printed result stays), only the targets `RUST_LOG` names when it is set, and iceoryx2's own
/// log comes through it as target `iceoryx2` (its warning about a missing configuration file
/// shows with -v, not by default). A `RUST_LOG` that is not a filter is said and replaced.
#[test]
fn diagnostics_follow_verbosity_quiet_and_rust_log() {
    let run = |pre: &[&str], rust_log: Option<&str>| {
        let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_slp"));
        c.args(pre)
            .args(["run", "--scripted", "--scenario", "one-box"])
            .env_remove("RUST_LOG")
            .env_remove("IOX2_LOG_LEVEL");
        if let Some(spec) = rust_log {
            c.env("RUST_LOG", spec);
        }
        let o = c.output().unwrap();
        assert!(o.status.success(), "{pre:?} {rust_log:?}: {}", stderr(&o));
        assert!(
            String::from_utf8_lossy(&o.stdout).contains("box displacement"),
            "{pre:?} {rust_log:?}: the result is printed"
        );
        stderr(&o)
    };
    let plain = run(&[], None);
    assert!(
        plain.contains("\nslp planner: ") && plain.contains("\nslp control: "),
        "{plain}"
    );
    assert!(!plain.contains("iceoryx2"), "{plain}");
    let quiet = run(&["-q"], None);
    assert!(
        !quiet.contains("slp planner") && !quiet.contains("slp control"),
        "{quiet}"
    );
    let verbose = run(&["-v"], None);
    assert!(verbose.contains("iceoryx2 WARN: "), "{verbose}");
    let control_only = run(&[], Some("slp::control=info"));
    assert!(
        control_only.contains("slp control: ") && !control_only.contains("slp planner"),
        "{control_only}"
    );
    let garbage = run(&[], Some("slp::control=[[["));
    assert!(
        garbage.contains("RUST_LOG=slp::control=[[[ is not a filter"),
        "{garbage}"
    );
    assert!(garbage.contains("slp planner: "), "{garbage}");
}
