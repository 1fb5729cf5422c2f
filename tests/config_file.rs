//! The stack's configuration file (`--config FILE`, `slp config`): the printed defaults are a
//! valid file, a value set in a file reaches the stack, and bad files are refused with their
//! line by every command that takes one, before anything runs.
#![allow(clippy::unwrap_used)]

#[path = "common/bin.rs"]
mod bin;
use bin::{slp, stderr, temp_file};

fn stdout(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

#[test]
fn the_printed_defaults_are_a_file_that_checks_with_nothing_changed() {
    let o = slp(&["config", "--print-defaults"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    for section in [
        "[controller]",
        "[ik]",
        "[runner]",
        "[watchdog]",
        "[force]",
        "[hinge]",
        "[perception]",
        "[executor]",
        "[planner]",
    ] {
        assert!(text.lines().any(|l| l == section), "{section} in\n{text}");
    }
    let p = temp_file("defaults.toml", &text);
    let o = slp(&["config", "--check", p.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stdout(&o).contains("ok (0 key(s) off their defaults)"),
        "{}",
        stdout(&o)
    );
    let p = temp_file(
        "two.toml",
        "[executor]\nmax_refused = 2\n[planner]\npush_speed_m_s = 0.03\n",
    );
    let o = slp(&["config", "--check", p.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stdout(&o)
            .contains("2 key(s) off their defaults: executor.max_refused, planner.push_speed_m_s"),
        "{}",
        stdout(&o)
    );
}

/// A file whose value is out of its range, or whose key is unknown, is refused by `slp config
/// --check` and by every command that runs the stack, exit 2, naming the line and the key, and
/// nothing runs.
#[test]
fn a_bad_file_is_refused_with_its_line_by_every_command_that_takes_one() {
    let out_of_range = temp_file(
        "range.toml",
        "# a comment\n[controller]\nkd = [0.05, 0.05, 0.05, 0.05, 0.05, 0.05, -1.0]\n",
    );
    let unknown = temp_file("unknown.toml", "[watchdog]\nstale_ticks = 5\nstale = 3\n");
    let garbage = temp_file("garbage.toml", "\u{0}\u{1}[[[ not toml");
    let cases = [
        (&out_of_range, "line 3: controller.kd is"),
        (&unknown, "line 3 (`stale = 3`): unknown field `stale`"),
        (&garbage, "line 1"),
    ];
    for (file, want) in cases {
        let f = file.to_str().unwrap();
        let commands: [&[&str]; 8] = [
            &["config", "--check", f],
            &["survey", "--gen", "--count", "1", "--config", f],
            &["run", "--scenario", "one-box", "--config", f],
            &["track", "--scenario", "one-box", "--config", f],
            &["node", "control", "--config", f],
            &["node", "planner", "--mission", "--config", f],
            &["node", "perception", "--config", f],
            &["learn", "--config", f],
        ];
        for args in commands {
            let o = slp(args);
            assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
            let e = stderr(&o);
            assert!(e.contains(f) && e.contains(want), "{args:?}: {e}");
            assert!(o.stdout.is_empty(), "{args:?}: nothing runs");
        }
    }
    let o = slp(&["run", "--config", "/nonexistent/slp/stack.toml"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("/nonexistent/slp/stack.toml"),
        "{}",
        stderr(&o)
    );
    let o = slp(&["config"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
}

fn tracking_error_m(args: &[&str]) -> (f64, serde_json::Value) {
    let o = slp(args);
    assert!(o.status.success(), "{args:?}: {}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    (v["max_tracking_error_m"].as_f64().unwrap(), v)
}

/// The PD gains of a file reach the control loop, with and without the nodes: a tenth of the
/// default position gain lets the scripted push lag its reference by far more (measured:
/// 0.53 mm against 0.025 mm on one-box), and the push still moves the box.
#[test]
fn gains_set_in_the_file_change_how_the_control_loop_tracks() {
    let low = temp_file(
        "low-gain.toml",
        "[controller]\nkp_per_s = [4.0, 4.0, 4.0, 4.0, 4.0, 4.0, 4.0]\n",
    );
    let low = low.to_str().unwrap();
    let (default, _) = tracking_error_m(&["track", "--scenario", "one-box", "--json"]);
    let (tracked, report) =
        tracking_error_m(&["track", "--scenario", "one-box", "--json", "--config", low]);
    let (noded, _) = tracking_error_m(&[
        "run",
        "--scripted",
        "--scenario",
        "one-box",
        "--json",
        "--config",
        low,
    ]);
    assert!(
        tracked > 5.0 * default && noded > 5.0 * default,
        "default {default} m, with the file {tracked} m (track), {noded} m (nodes)"
    );
    assert!(
        report["box_displacement_m"].as_f64().unwrap() > 0.03,
        "{report}"
    );
}

/// `slp run --json --no-report` of one-box with the configuration file `f`.
fn one_box_mission(f: &std::path::Path) -> std::process::Output {
    let f = f.to_str().unwrap();
    slp(&[
        "run",
        "--scenario",
        "one-box",
        "--json",
        "--no-report",
        "--config",
        f,
    ])
}

/// The planner's and the executor's keys reach the mission: with one RRT iteration, one attempt
/// and no pushing toward the goal without a plan, one-box (which the defaults solve in two
/// pushes) stops on "no plan" before its first push, and the report records the configuration
/// the run had.
#[test]
fn a_planner_budget_set_in_the_file_ends_the_mission_and_the_report_records_it() {
    let f = temp_file(
        "no-plan.toml",
        "[planner]\nmax_iterations = 1\nattempts = 1\n\n[executor]\ntoward_goal_without_plan = false\n",
    );
    let o = one_box_mission(&f);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["stop"]["reason"], "no_plan", "{r}");
    assert!(
        r["stop"]["message"]
            .as_str()
            .unwrap()
            .contains("within 1 iterations"),
        "{r}"
    );
    assert_eq!(r["pushes"], 0);
    assert_eq!(r["config"]["planner"]["max_iterations"], 1);
    assert_eq!(r["config"]["planner"]["attempts"], 1);
    assert_eq!(r["config"]["executor"]["toward_goal_without_plan"], false);
    assert_eq!(
        r["config"]["controller"]["velocity_margin"], 0.8,
        "the rest at its defaults"
    );
}

/// The perception keys reach the perception node: with the threshold above every top face (the
/// simulated camera's are near grey 215) the camera is calibrated (the marker is brighter) but
/// the first look sees no box, and the run stops with a fault before any push.
#[test]
fn a_threshold_set_in_the_file_reaches_the_perception_node() {
    let f = temp_file("threshold.toml", "[perception]\nthreshold = 250\n");
    let o = one_box_mission(&f);
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(e.contains("box 0 is not seen by the camera"), "{e}");
}
