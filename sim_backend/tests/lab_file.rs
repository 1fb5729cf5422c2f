//! Lab files: scenario files whose boxes may leave out their start, mass and friction. They are
//! validated as strictly as scenario files, every scenario file is one, and a scenario file
//! still needs every key.
#![allow(clippy::unwrap_used)]

use slp_hal::PlanarPose;
use slp_sim::scenario::{LabScenario, Scenario, ScenarioError};

/// What a lab knows of two boxes: sizes and goals; box 1 has a rough start. Line numbers
/// matter: the tests edit lines by number.
const LAB: &str = "\
[table]
center = [0.45, 0.0]
size = [0.50, 0.70]
[[box]]
size = [0.10, 0.06, 0.05]
goal = [0.50, 0.10, -0.40]
[[box]]
size = [0.08, 0.08, 0.05]
start = [0.55, -0.02, 0.0]
goal = [0.42, 0.22, 0.0]
";

fn set_line(text: &str, line: usize, new: &str) -> String {
    let mut lines: Vec<&str> = text.lines().collect();
    lines[line - 1] = new;
    lines.join("\n") + "\n"
}

/// `text` as a lab file must be refused at `field`, `line`, with `words` in the message.
fn refused(text: &str, field: &str, line: usize, words: &str) -> ScenarioError {
    let err = LabScenario::from_toml_str(text, "lab").unwrap_err();
    assert_eq!(err.field(), Some(field), "{err}");
    assert_eq!(err.line(), Some(line), "{err}");
    assert!(err.to_string().contains(words), "{err}");
    err
}

#[test]
fn a_lab_file_gives_sizes_and_goals_and_optional_starts() {
    let lab = LabScenario::from_toml_str(LAB, "lab").unwrap();
    assert_eq!(lab.boxes.len(), 2);
    assert_eq!(lab.boxes[0].start, None);
    assert_eq!(lab.boxes[1].start, Some(PlanarPose::new(0.55, -0.02, 0.0)));
    assert_eq!(lab.boxes[0].size_m, [0.10, 0.06, 0.05]);
    assert_eq!(lab.boxes[0].goal, PlanarPose::new(0.50, 0.10, -0.40));
    assert_eq!(
        lab.camera.resolution,
        [640, 480],
        "defaults as in a scenario file"
    );
    assert!(
        lab.clone()
            .without_starts()
            .boxes
            .iter()
            .all(|b| b.start.is_none())
    );
}

#[test]
fn a_lab_file_is_not_a_scenario_file() {
    let err = Scenario::from_toml_str(LAB, "lab").unwrap_err();
    assert!(matches!(err, ScenarioError::MissingKey { .. }), "{err}");
    assert_eq!(err.field(), Some("box[0].mass"));
    assert_eq!(err.line(), Some(4), "at the box's header: {err}");
    let with_truth = set_line(
        LAB,
        5,
        "size = [0.10, 0.06, 0.05]\nmass = 0.4\nfriction = 0.3",
    );
    let err = Scenario::from_toml_str(&with_truth, "lab").unwrap_err();
    assert_eq!(err.field(), Some("box[0].start"), "{err}");
}

#[test]
fn every_scenario_file_is_a_lab_file_of_the_same_table() {
    for name in Scenario::builtin_names() {
        let s = Scenario::builtin(name).unwrap();
        let text = toml::to_string(&s).unwrap();
        let lab = LabScenario::from_toml_str(&text, name).unwrap();
        assert_eq!(lab, s.lab(), "{name}");
        let without = lab.clone().without_starts();
        let back = LabScenario::from_toml_str(&without.to_toml().unwrap(), name).unwrap();
        assert_eq!(back, without, "{name}: a lab file written reads back");
        assert_eq!(LabScenario::resolve(name).unwrap(), s.lab(), "{name}");
        for (b, l) in s.boxes.iter().zip(&lab.boxes) {
            assert_eq!(l.start, Some(b.start));
        }
    }
}

#[test]
fn a_lab_file_is_checked_as_strictly_as_a_scenario_file() {
    refused(
        &set_line(LAB, 6, "goal = [0.90, 0.10, 0.0]"),
        "box[0].goal",
        6,
        "outside",
    );
    refused(
        &set_line(LAB, 9, "start = [0.55, 0.5, 0.0]"),
        "box[1].start",
        9,
        "outside",
    );
    refused(
        &set_line(LAB, 9, "start = [0.55, nan, 0.0]"),
        "box[1].start",
        9,
        "NaN",
    );
    refused(
        &set_line(LAB, 9, "start = [0.55, 0.0]"),
        "box[1].start",
        9,
        "length 2",
    );
    refused(
        &set_line(LAB, 5, "size = [0.10, -0.06, 0.05]"),
        "box[0].size",
        5,
        "-0.06",
    );
    refused(
        &set_line(LAB, 6, "goal = [0.44, 0.21, 0.0]"),
        "box[1].goal",
        10,
        "overlap",
    );
    refused(
        &set_line(LAB, 6, "gaol = [0.5, 0.1, 0.0]"),
        "box[0].gaol",
        6,
        "unknown",
    );
    let truth = |line: &str| set_line(LAB, 6, &format!("{line}\ngoal = [0.50, 0.10, -0.40]"));
    refused(&truth("mass = -1.0"), "box[0].mass", 6, "-1");
    refused(&truth("friction = 3.0"), "box[0].friction", 6, "(0, 2]");
    let err = LabScenario::from_toml_str(
        "[[box]]\nsize = [0.1, 0.1, 0.1]\ngoal = [0.4, 0.0, 0.0]\n",
        "lab",
    )
    .unwrap_err();
    assert!(
        err.to_string().contains("missing required section `table`"),
        "{err}"
    );
}

#[test]
fn a_hinge_in_a_lab_file_needs_the_starts_of_its_boxes() {
    let text = format!("{LAB}[[hinge]]\nboxes = [0, 1]\nanchor = [0.5, 0.0]\n");
    let err = refused(&text, "hinge[0].anchor", 13, "box 0 has no `start`");
    assert!(matches!(err, ScenarioError::InvalidValue { .. }), "{err}");
}

#[test]
fn a_missing_lab_file_is_named() {
    let err = LabScenario::resolve("no/such/lab.toml").unwrap_err();
    assert!(matches!(err, ScenarioError::Read { .. }), "{err}");
    assert!(err.to_string().contains("no/such/lab.toml"), "{err}");
}
