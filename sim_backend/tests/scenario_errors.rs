//! Scenario loading and validation: every rule of `docs/scenario-format.md` rejects a small bad
//! file with an error naming the field and the line, and the built-in scenarios are valid.
#![allow(clippy::unwrap_used)]

use proptest::prelude::*;
use slp_hal::PlanarPose;
use slp_sim::scenario::{Scenario, ScenarioError};

/// Two valid boxes of the format example. Line numbers matter: the tests edit lines by number.
const TWO_BOXES: &str = "\
[table]
center = [0.45, 0.0]
size = [0.50, 0.70]
[[box]]
size = [0.10, 0.06, 0.05]
mass = 0.40
friction = 0.35
start = [0.38, -0.15, 0.30]
goal = [0.50, 0.10, -0.40]
[[box]]
size = [0.08, 0.08, 0.05]
mass = 0.30
friction = 0.50
start = [0.55, -0.02, 0.0]
goal = [0.42, 0.22, 0.0]
";

/// The hinge example of the format: the anchor is inside box 0, box 1's goal agrees with it.
const HINGED: &str = "\
[table]
center = [0.45, 0.0]
size = [0.50, 0.70]
[[box]]
size = [0.08, 0.05, 0.04]
mass = 0.30
friction = 0.40
start = [0.35, 0.10, 0.0]
goal = [0.45, -0.10, -0.3]
[[box]]
size = [0.08, 0.05, 0.04]
mass = 0.30
friction = 0.40
start = [0.435, 0.10, 0.0]
goal = [0.5312, -0.1251, -0.3]
[[hinge]]
boxes = [0, 1]
anchor = [0.388, 0.10]
";

/// `text` with its 1-based line `line` replaced by `new`.
fn set_line(text: &str, line: usize, new: &str) -> String {
    let mut lines: Vec<&str> = text.lines().collect();
    assert!(line >= 1 && line <= lines.len(), "no line {line}");
    lines[line - 1] = new;
    lines.join("\n") + "\n"
}

/// `text` with `extra` appended.
fn append(text: &str, extra: &str) -> String {
    format!("{text}{extra}")
}

fn load(text: &str) -> Result<Scenario, ScenarioError> {
    Scenario::from_toml_str(text, "bad-scenario")
}

/// Asserts that `text` is rejected with `field` at `line`, and that the message names the
/// scenario, the field and the line and contains `needle`.
#[track_caller]
fn assert_rejected(text: &str, field: &str, line: usize, needle: &str) -> ScenarioError {
    let err = match load(text) {
        Ok(_) => panic!("accepted, expected an error on `{field}` at line {line}:\n{text}"),
        Err(e) => e,
    };
    let msg = err.to_string();
    assert_eq!(err.field(), Some(field), "field of: {msg}");
    assert_eq!(err.line(), Some(line), "line of: {msg}");
    assert!(msg.contains("bad-scenario"), "no scenario name in: {msg}");
    assert!(msg.contains(field), "no field in: {msg}");
    assert!(msg.contains(&format!("line {line}")), "no line in: {msg}");
    assert!(msg.contains(needle), "`{needle}` not in: {msg}");
    err
}

#[test]
fn the_bases_are_valid() {
    let s = load(TWO_BOXES).unwrap();
    assert_eq!(s.boxes.len(), 2);
    let h = load(HINGED).unwrap();
    assert_eq!(h.hinges[0].boxes, [0, 1]);
}

#[test]
fn defaults_fill_the_optional_sections() {
    let s = load(TWO_BOXES).unwrap();
    assert_eq!(s.name, "bad-scenario");
    assert_eq!(s.seed, 0);
    assert_eq!(s.camera.height_m, 1.2);
    assert_eq!(s.camera.resolution, [640, 480]);
    assert_eq!(s.camera.fov_deg, 60.0);
    assert_eq!(s.camera.noise_std, 0.0);
    assert_eq!(s.camera.tilt_deg, 0.0);
    assert_eq!(s.camera.lighting_gradient, 0.0);
    assert_eq!(s.camera.blur_px, 0.0);
    assert_eq!(s.pusher.radius_m, 0.015);
    assert!(s.hinges.is_empty());
    assert_eq!(s.goal_tolerance.position_m, 0.01);
    assert_eq!(s.goal_tolerance.angle_rad, 0.087);
    assert_eq!(s.limits.max_pushes, 60);
    assert_eq!(s.boxes[1].start, PlanarPose::new(0.55, -0.02, 0.0));
}

#[test]
fn partial_sections_keep_the_other_defaults_and_integers_are_numbers() {
    let s = load(&append(
        &set_line(TWO_BOXES, 6, "mass = 1"),
        "name = \"ignored\"\n[camera]\nnoise_std = 3\n",
    ));
    // `name` after a table header belongs to that table: rejected, so put it at the top.
    assert_eq!(s.unwrap_err().field(), Some("box[1].name"));
    let s = load(&format!(
        "name = \"mine\"\nseed = 42\n{}[camera]\nnoise_std = 3\n",
        set_line(TWO_BOXES, 6, "mass = 1")
    ))
    .unwrap();
    assert_eq!(s.name, "mine");
    assert_eq!(s.seed, 42);
    assert_eq!(s.boxes[0].mass_kg, 1.0);
    assert_eq!(s.camera.noise_std, 3.0);
    assert_eq!(s.camera.height_m, 1.2);
}

// ----- overlaps ---------------------------------------------------------------------------------

#[test]
fn boxes_overlapping_at_start() {
    let text = set_line(TWO_BOXES, 14, "start = [0.40, -0.13, 0.0]");
    let err = assert_rejected(
        &text,
        "box[1].start",
        14,
        "overlaps box 0 at their start poses",
    );
    assert!(matches!(
        err,
        ScenarioError::Overlap {
            box_id: 1,
            other_id: 0,
            ..
        }
    ));
}

#[test]
fn boxes_overlapping_at_goal() {
    let text = set_line(TWO_BOXES, 15, "goal = [0.52, 0.12, 0.0]");
    let err = assert_rejected(
        &text,
        "box[1].goal",
        15,
        "overlaps box 0 at their goal poses",
    );
    assert!(matches!(
        err,
        ScenarioError::Overlap {
            pose_kind: "goal",
            ..
        }
    ));
}

#[test]
fn touching_boxes_do_not_overlap() {
    // Box 0 spans x 0.25..0.35, box 1 spans 0.35..0.43 at the start.
    let text = set_line(TWO_BOXES, 8, "start = [0.30, 0.0, 0.0]");
    let text = set_line(&text, 14, "start = [0.39, 0.0, 0.0]");
    load(&text).unwrap();
    // 0.1 mm further in, they do.
    let text = set_line(&text, 14, "start = [0.3899, 0.0, 0.0]");
    assert_rejected(&text, "box[1].start", 14, "overlaps");
}

#[test]
fn overlap_test_is_exact_for_rotated_boxes() {
    // Both turned 45 degrees, side by side across their breadth with a 1 cm gap: their
    // axis-aligned bounding boxes overlap, the boxes do not.
    let d = 0.07 / std::f64::consts::SQRT_2;
    let text = set_line(TWO_BOXES, 8, "start = [0.40, 0.0, 0.7853981633974483]");
    let text = set_line(&text, 11, "size = [0.10, 0.06, 0.05]");
    let text = set_line(
        &text,
        14,
        &format!("start = [{}, {}, 0.7853981633974483]", 0.40 - d, d),
    );
    load(&text).unwrap();
    // With a 5 mm overlap instead of the gap, rejected.
    let d = 0.055 / std::f64::consts::SQRT_2;
    let text = set_line(
        &text,
        14,
        &format!("start = [{}, {}, 0.7853981633974483]", 0.40 - d, d),
    );
    assert_rejected(&text, "box[1].start", 14, "overlaps box 0");
}

// ----- the table ----------------------------------------------------------------------------------

#[test]
fn start_off_the_table() {
    // The table spans x 0.20..0.70; this footprint reaches x = 0.19.
    let text = set_line(TWO_BOXES, 8, "start = [0.24, 0.0, 0.0]");
    let err = assert_rejected(&text, "box[0].start", 8, "start pose leaves the table");
    assert!(matches!(err, ScenarioError::OffTable { box_id: 0, .. }));
}

#[test]
fn goal_off_the_table() {
    // The table spans y -0.35..0.35; this footprint reaches y = 0.36.
    let text = set_line(TWO_BOXES, 9, "goal = [0.50, 0.33, 0.0]");
    assert_rejected(&text, "box[0].goal", 9, "goal pose leaves the table");
}

#[test]
fn rotation_can_push_a_footprint_off_the_table() {
    // Centred 4 cm from the edge: fine when aligned (half breadth 3 cm), off when turned 90
    // degrees (half length 5 cm).
    let text = set_line(TWO_BOXES, 8, "start = [0.38, -0.31, 0.0]");
    load(&text).unwrap();
    let text = set_line(TWO_BOXES, 8, "start = [0.38, -0.31, 1.5707963]");
    assert_rejected(&text, "box[0].start", 8, "leaves the table");
}

#[test]
fn box_larger_than_the_table() {
    let text = set_line(TWO_BOXES, 5, "size = [0.90, 0.06, 0.05]");
    let err = assert_rejected(
        &text,
        "box[0].size",
        5,
        "fits the 0.5 x 0.7 m table in no orientation",
    );
    assert!(matches!(
        err,
        ScenarioError::BoxLargerThanTable { box_id: 0, .. }
    ));
}

#[test]
fn a_long_box_that_fits_only_diagonally_is_not_larger_than_the_table() {
    // 0.75 m exceeds both table sides (0.50 x 0.70) but fits turned 1.1 rad.
    let one = "\
[table]
center = [0.45, 0.0]
size = [0.50, 0.70]
[[box]]
size = [0.75, 0.02, 0.02]
mass = 0.40
friction = 0.35
start = [0.45, 0.0, 1.1]
goal = [0.45, 0.0, 1.1]
";
    load(one).unwrap();
    // Aligned with x it is off the table, but that is the pose's fault, not the size's.
    let text = set_line(one, 8, "start = [0.45, 0.0, 0.0]");
    assert_rejected(&text, "box[0].start", 8, "leaves the table");
}

#[test]
fn table_size_not_positive() {
    for bad in ["size = [0.50, 0.0]", "size = [-0.5, 0.70]"] {
        let text = set_line(TWO_BOXES, 3, bad);
        let err = assert_rejected(&text, "table.size", 3, "must be positive");
        assert!(matches!(err, ScenarioError::NotPositive { .. }));
    }
}

// ----- sizes, masses, friction ------------------------------------------------------------------

#[test]
fn box_size_not_positive_in_any_dimension() {
    for bad in [
        "size = [0.0, 0.06, 0.05]",
        "size = [0.10, -0.06, 0.05]",
        "size = [0.10, 0.06, 0.0]",
    ] {
        let text = set_line(TWO_BOXES, 11, bad);
        assert_rejected(&text, "box[1].size", 11, "must be positive");
    }
}

#[test]
fn box_mass_not_positive() {
    for bad in ["mass = 0.0", "mass = -0.3"] {
        let text = set_line(TWO_BOXES, 12, bad);
        assert_rejected(&text, "box[1].mass", 12, "must be positive");
    }
}

#[test]
fn friction_outside_zero_two() {
    for bad in ["friction = 0.0", "friction = -0.1", "friction = 2.01"] {
        let text = set_line(TWO_BOXES, 13, bad);
        let err = assert_rejected(&text, "box[1].friction", 13, "is outside (0, 2]");
        assert!(matches!(err, ScenarioError::OutOfRange { .. }));
    }
    load(&set_line(TWO_BOXES, 13, "friction = 2.0")).unwrap();
}

// ----- camera, pusher, tolerances, limits -------------------------------------------------------

/// `TWO_BOXES` plus a `[camera]` on line 16 and the given key on line 17.
fn with_camera(line: &str) -> String {
    append(TWO_BOXES, &format!("[camera]\n{line}\n"))
}

#[test]
fn camera_height_not_positive() {
    for bad in ["height = 0.0", "height = -1.2"] {
        assert_rejected(&with_camera(bad), "camera.height", 17, "must be positive");
    }
}

#[test]
fn camera_resolution_not_positive() {
    assert_rejected(
        &with_camera("resolution = [640, 0]"),
        "camera.resolution",
        17,
        "must be positive",
    );
    // A negative count is not even a valid u32: a type error, still located.
    let err = assert_rejected(
        &with_camera("resolution = [-640, 480]"),
        "camera.resolution",
        17,
        "-640",
    );
    assert!(matches!(err, ScenarioError::InvalidValue { .. }));
}

#[test]
fn camera_fov_not_positive_or_not_below_180() {
    assert_rejected(
        &with_camera("fov_deg = 0.0"),
        "camera.fov_deg",
        17,
        "must be positive",
    );
    for bad in ["fov_deg = 180.0", "fov_deg = 200"] {
        assert_rejected(&with_camera(bad), "camera.fov_deg", 17, "outside (0, 180)");
    }
    load(&with_camera("fov_deg = 179.9")).unwrap();
}

#[test]
fn camera_noise_negative() {
    let err = assert_rejected(
        &with_camera("noise_std = -1.0"),
        "camera.noise_std",
        17,
        "must not be negative",
    );
    assert!(matches!(err, ScenarioError::Negative { .. }));
    load(&with_camera("noise_std = 0.0")).unwrap();
}

#[test]
fn camera_optional_imperfections_are_range_checked() {
    assert_rejected(
        &with_camera("tilt_deg = 90.0"),
        "camera.tilt_deg",
        17,
        "(-90, 90)",
    );
    assert_rejected(
        &with_camera("lighting_gradient = 1.5"),
        "camera.lighting_gradient",
        17,
        "[0, 1]",
    );
    assert_rejected(
        &with_camera("blur_px = -0.5"),
        "camera.blur_px",
        17,
        "must not be negative",
    );
    let s = load(&append(
        TWO_BOXES,
        "[camera]\ntilt_deg = -5.0\nlighting_gradient = 0.2\nblur_px = 1.5\n",
    ))
    .unwrap();
    assert_eq!(s.camera.tilt_deg, -5.0);
    assert_eq!(s.camera.lighting_gradient, 0.2);
    assert_eq!(s.camera.blur_px, 1.5);
}

#[test]
fn pusher_radius_not_positive() {
    for bad in ["radius = 0.0", "radius = -0.015"] {
        let text = append(TWO_BOXES, &format!("[pusher]\n{bad}\n"));
        assert_rejected(&text, "pusher.radius", 17, "must be positive");
    }
}

#[test]
fn goal_tolerance_not_positive() {
    let text = append(TWO_BOXES, "[goal_tolerance]\nposition = 0.0\n");
    assert_rejected(&text, "goal_tolerance.position", 17, "must be positive");
    let text = append(
        TWO_BOXES,
        "[goal_tolerance]\nposition = 0.02\nangle = -0.1\n",
    );
    assert_rejected(&text, "goal_tolerance.angle", 18, "must be positive");
}

#[test]
fn max_pushes_zero() {
    let text = append(TWO_BOXES, "[limits]\nmax_pushes = 0\n");
    assert_rejected(&text, "limits.max_pushes", 17, "must be positive");
}

// ----- hinges -------------------------------------------------------------------------------------

#[test]
fn hinge_names_a_missing_box() {
    let text = set_line(HINGED, 17, "boxes = [0, 2]");
    let err = assert_rejected(
        &text,
        "hinge[0].boxes",
        17,
        "names box 2, but the scenario has only 2 boxes",
    );
    assert!(matches!(
        err,
        ScenarioError::HingeUnknownBox { box_id: 2, .. }
    ));
}

#[test]
fn hinge_names_the_same_box_twice() {
    let text = set_line(HINGED, 17, "boxes = [1, 1]");
    let err = assert_rejected(&text, "hinge[0].boxes", 17, "joins box 1 to itself");
    assert!(matches!(err, ScenarioError::HingeSameBox { box_id: 1, .. }));
}

#[test]
fn hinge_anchor_outside_both_footprints() {
    // Between the two boxes (box 0 ends at x 0.39, box 1 starts at 0.395).
    let text = set_line(HINGED, 18, "anchor = [0.392, 0.10]");
    let err = assert_rejected(
        &text,
        "hinge[0].anchor",
        18,
        "lies in neither box 0's nor box 1's",
    );
    assert!(matches!(err, ScenarioError::AnchorOutside { .. }));
    // Inside box 1 instead is fine too; the goals still agree because both boxes turn alike.
    load(&set_line(HINGED, 18, "anchor = [0.398, 0.10]")).unwrap();
}

#[test]
fn a_goal_that_breaks_the_hinge() {
    // Box 1's goal 1 cm further along x: the anchor's two images land 1 cm apart.
    let text = set_line(HINGED, 15, "goal = [0.5412, -0.1251, -0.3]");
    let err = assert_rejected(&text, "box[1].goal", 15, "breaks hinge 0");
    let ScenarioError::HingeBrokenAtGoal { gap_m, .. } = err else {
        panic!("wrong variant");
    };
    assert!((gap_m - 0.010).abs() < 1e-4, "gap {gap_m}");
    // 1.5 mm off is within the 2 mm rule, 2.5 mm is not.
    load(&set_line(HINGED, 15, "goal = [0.5327, -0.1251, -0.3]")).unwrap();
    assert_rejected(
        &set_line(HINGED, 15, "goal = [0.5337, -0.1251, -0.3]"),
        "box[1].goal",
        15,
        "2.5 mm apart",
    );
}

#[test]
fn a_goal_turning_one_hinged_box_alone_breaks_the_hinge() {
    // Box 1 turned 0.1 rad less than box 0 about its own centre: no overlap (5 mm gap), but its
    // image of the anchor, 47 mm from its centre, moves about 4.7 mm.
    let text = set_line(HINGED, 15, "goal = [0.5312, -0.1251, -0.2]");
    assert_rejected(&text, "box[1].goal", 15, "breaks hinge 0");
}

// ----- non-finite numbers -------------------------------------------------------------------------

#[test]
fn nan_and_infinity_anywhere() {
    let cases: [(&str, usize, &str, &str); 8] = [
        (TWO_BOXES, 2, "center = [nan, 0.0]", "table.center"),
        (TWO_BOXES, 3, "size = [inf, 0.70]", "table.size"),
        (TWO_BOXES, 5, "size = [0.10, nan, 0.05]", "box[0].size"),
        (TWO_BOXES, 6, "mass = nan", "box[0].mass"),
        (TWO_BOXES, 7, "friction = +inf", "box[0].friction"),
        (TWO_BOXES, 8, "start = [0.38, -inf, 0.30]", "box[0].start"),
        (TWO_BOXES, 9, "goal = [0.50, 0.10, -nan]", "box[0].goal"),
        (HINGED, 18, "anchor = [0.388, inf]", "hinge[0].anchor"),
    ];
    for (base, line, new, field) in cases {
        let err = assert_rejected(&set_line(base, line, new), field, line, "must be finite");
        assert!(matches!(err, ScenarioError::NonFinite { .. }), "{err}");
    }
    for (section, key) in [
        ("camera", "height"),
        ("camera", "fov_deg"),
        ("camera", "noise_std"),
        ("camera", "tilt_deg"),
        ("camera", "lighting_gradient"),
        ("camera", "blur_px"),
        ("pusher", "radius"),
        ("goal_tolerance", "position"),
        ("goal_tolerance", "angle"),
    ] {
        for lit in ["nan", "inf", "-inf"] {
            let text = append(TWO_BOXES, &format!("[{section}]\n{key} = {lit}\n"));
            assert_rejected(&text, &format!("{section}.{key}"), 17, "must be finite");
        }
    }
}

// ----- format errors ------------------------------------------------------------------------------

#[test]
fn unknown_key_in_a_box() {
    let text = set_line(TWO_BOXES, 13, "colour = \"red\"");
    let text = append(&text, "");
    // Replacing friction with colour: the unknown key is what is reported, at its line.
    let err = assert_rejected(&text, "box[1].colour", 13, "unknown key");
    assert!(
        err.to_string().contains("`friction`"),
        "lists the allowed keys: {err}"
    );
}

#[test]
fn unknown_top_level_key_and_section() {
    let text = format!("colour = 3\n{TWO_BOXES}");
    assert_rejected(&text, "colour", 1, "unknown key");
    let text = append(TWO_BOXES, "[lights]\nlux = 300\n");
    assert_rejected(&text, "lights", 16, "unknown key");
    let text = append(TWO_BOXES, "[camera]\nheight = 1.0\nzoom = 2\n");
    assert_rejected(&text, "camera.zoom", 18, "unknown key");
}

#[test]
fn syntax_error() {
    let text = set_line(TWO_BOXES, 12, "mass = 0.30.1");
    let err = load(&text).unwrap_err();
    assert!(matches!(err, ScenarioError::Syntax { .. }), "{err}");
    assert_eq!(err.line(), Some(12));
    assert_eq!(err.field(), None);
    let msg = err.to_string();
    assert!(
        msg.contains("bad-scenario, line 12: TOML syntax error"),
        "{msg}"
    );

    let text = set_line(TWO_BOXES, 8, "start = [0.38, -0.15, 0.30");
    let err = load(&text).unwrap_err();
    assert!(matches!(err, ScenarioError::Syntax { .. }), "{err}");
    // The parser notices the missing `]` at the next token, on the next line.
    assert_eq!(err.line(), Some(9), "{err}");
}

#[test]
fn missing_required_sections() {
    let no_table = TWO_BOXES.lines().skip(3).collect::<Vec<_>>().join("\n");
    let err = load(&no_table).unwrap_err();
    assert!(matches!(err, ScenarioError::MissingSection { .. }), "{err}");
    assert_eq!(err.field(), Some("table"));
    assert_eq!(err.line(), None, "a section that is not there has no line");
    assert!(
        err.to_string().contains("missing required section `table`"),
        "{err}"
    );

    let no_box = TWO_BOXES.lines().take(3).collect::<Vec<_>>().join("\n");
    let err = load(&no_box).unwrap_err();
    assert_eq!(err.field(), Some("box"));
    assert!(err.to_string().contains("at least one `[[box]]`"), "{err}");

    let err = load(&format!("box = []\n{no_box}")).unwrap_err();
    assert_eq!(err.field(), Some("box"));
    assert_eq!(err.line(), Some(1));
}

#[test]
fn missing_required_key() {
    // Box 1 without `mass`: reported at its `[[box]]` header.
    let text = set_line(TWO_BOXES, 12, "");
    let err = assert_rejected(&text, "box[1].mass", 10, "missing required key");
    assert!(matches!(err, ScenarioError::MissingKey { .. }));
    let text = set_line(TWO_BOXES, 2, "");
    assert_rejected(&text, "table.center", 1, "missing required key");
}

#[test]
fn wrong_type_is_located() {
    let text = set_line(TWO_BOXES, 6, "mass = \"heavy\"");
    let err = assert_rejected(&text, "box[0].mass", 6, "invalid type: string");
    assert!(matches!(err, ScenarioError::InvalidValue { .. }));
    let text = set_line(TWO_BOXES, 5, "size = [0.10, 0.06]");
    assert_rejected(&text, "box[0].size", 5, "length 2");
    let text = format!("seed = -1\n{TWO_BOXES}");
    assert_rejected(&text, "seed", 1, "-1");
}

// ----- files, built-ins, resolve --------------------------------------------------------------

#[test]
fn every_builtin_loads_and_validates() {
    assert_eq!(
        Scenario::builtin_names(),
        &["three-boxes", "one-box", "hinged-pair", "hinged-chain"]
    );
    for name in Scenario::builtin_names() {
        let s = Scenario::builtin(name).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(s.name, *name);
        s.validate().unwrap();
    }
    let three = Scenario::builtin("three-boxes").unwrap();
    assert_eq!((three.seed, three.boxes.len()), (7, 3));
    let one = Scenario::builtin("one-box").unwrap();
    assert_eq!(one.seed, 1);
    assert_eq!(one.boxes[0].goal, PlanarPose::new(0.55, 0.05, 0.3));
    let hinged = Scenario::builtin("hinged-pair").unwrap();
    assert_eq!(hinged.hinges.len(), 1);
}

#[test]
fn builtin_files_match_the_assets_directory() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/scenarios");
    for name in Scenario::builtin_names() {
        let from_file = Scenario::load(&dir.join(format!("{name}.toml"))).unwrap();
        assert_eq!(from_file, Scenario::builtin(name).unwrap());
    }
}

/// Smallest distance between two non-overlapping convex polygons.
fn polygon_gap(a: &[[f64; 2]; 4], b: &[[f64; 2]; 4]) -> f64 {
    fn point_segment(p: [f64; 2], s0: [f64; 2], s1: [f64; 2]) -> f64 {
        let d = [s1[0] - s0[0], s1[1] - s0[1]];
        let t = (((p[0] - s0[0]) * d[0] + (p[1] - s0[1]) * d[1]) / (d[0] * d[0] + d[1] * d[1]))
            .clamp(0.0, 1.0);
        (p[0] - s0[0] - t * d[0]).hypot(p[1] - s0[1] - t * d[1])
    }
    let mut best = f64::INFINITY;
    for (p, q) in [(a, b), (b, a)] {
        for v in p {
            for k in 0..4 {
                best = best.min(point_segment(*v, q[k], q[(k + 1) % 4]));
            }
        }
    }
    best
}

#[test]
fn three_boxes_is_reachable_and_well_separated() {
    let s = Scenario::builtin("three-boxes").unwrap();
    assert_eq!(s.table.center, [0.45, 0.0]);
    assert_eq!(s.table.size, [0.50, 0.70]);
    let mut sizes: Vec<[f64; 3]> = s.boxes.iter().map(|b| b.size_m).collect();
    sizes.dedup();
    assert_eq!(sizes.len(), 3, "three different sizes");
    for (i, b) in s.boxes.iter().enumerate() {
        for pose in [b.start, b.goal] {
            for c in s.box_footprint_corners(i, &pose) {
                let r = c[0].hypot(c[1]);
                assert!(
                    (0.30..=0.70).contains(&r),
                    "box {i} corner at {r:.3} m from the base"
                );
            }
        }
    }
    for j in 0..s.boxes.len() {
        for i in 0..j {
            for start in [true, false] {
                let pose = |k: usize| {
                    if start {
                        s.boxes[k].start
                    } else {
                        s.boxes[k].goal
                    }
                };
                let gap = polygon_gap(
                    &s.box_footprint_corners(i, &pose(i)),
                    &s.box_footprint_corners(j, &pose(j)),
                );
                assert!(
                    gap >= 0.04,
                    "boxes {i} and {j}: gap {gap:.3} m (start: {start})"
                );
            }
        }
    }
}

#[test]
fn unknown_builtin_lists_the_names() {
    let err = Scenario::builtin("four-boxes").unwrap_err();
    let msg = err.to_string();
    assert!(matches!(err, ScenarioError::UnknownBuiltin { .. }));
    for name in Scenario::builtin_names() {
        assert!(msg.contains(name), "{msg}");
    }
    assert!(
        Scenario::resolve("four-boxes")
            .unwrap_err()
            .to_string()
            .contains("one-box")
    );
}

#[test]
fn load_names_the_file_and_defaults_the_name_to_the_stem() {
    let dir = std::env::temp_dir().join(format!("slp-scenario-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let good = dir.join("my-table.toml");
    std::fs::write(&good, TWO_BOXES).unwrap();
    let s = Scenario::load(&good).unwrap();
    assert_eq!(s.name, "my-table");
    let r = Scenario::resolve(good.to_str().unwrap()).unwrap();
    assert_eq!(r, s);

    let bad = dir.join("broken.toml");
    std::fs::write(&bad, set_line(TWO_BOXES, 13, "friction = 3.0")).unwrap();
    let err = Scenario::load(&bad).unwrap_err();
    let msg = err.to_string();
    assert!(msg.contains(&bad.display().to_string()), "{msg}");
    assert!(msg.contains("line 13"), "{msg}");
    assert_eq!(err.field(), Some("box[1].friction"));

    let missing = dir.join("nope.toml");
    let err = Scenario::load(&missing).unwrap_err();
    assert!(matches!(err, ScenarioError::Read { .. }));
    assert!(err.to_string().contains("nope.toml"), "{err}");
    let err = Scenario::resolve(missing.to_str().unwrap()).unwrap_err();
    assert!(matches!(err, ScenarioError::Read { .. }), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();

    assert_eq!(Scenario::resolve("one-box").unwrap().name, "one-box");
}

#[test]
fn serialize_writes_a_loadable_scenario_file() {
    for name in Scenario::builtin_names() {
        let s = Scenario::builtin(name).unwrap();
        let text = toml::to_string(&s).unwrap();
        let back =
            Scenario::from_toml_str(&text, "other").unwrap_or_else(|e| panic!("{e}\n{text}"));
        assert_eq!(back, s, "{text}");
    }
}

#[test]
fn validate_checks_scenarios_built_in_code() {
    let mut s = Scenario::builtin("one-box").unwrap();
    s.boxes[0].friction = 0.0;
    let err = s.validate().unwrap_err();
    assert_eq!(err.field(), Some("box[0].friction"));
    assert_eq!(err.line(), None);
    assert!(err.to_string().starts_with("one-box: "), "{err}");
}

#[test]
fn footprint_corners_follow_the_pose() {
    let s = Scenario::builtin("one-box").unwrap();
    let c = s.box_footprint_corners(0, &PlanarPose::new(0.5, 0.1, std::f64::consts::FRAC_PI_2));
    // Length 0.10 along world y, breadth 0.06 along world x after a quarter turn.
    let expect = [[0.47, 0.15], [0.47, 0.05], [0.53, 0.05], [0.53, 0.15]];
    for (got, want) in c.iter().zip(expect) {
        assert!(
            (got[0] - want[0]).abs() < 1e-12 && (got[1] - want[1]).abs() < 1e-12,
            "{c:?}"
        );
    }
}

// ----- robustness -------------------------------------------------------------------------------

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn garbage_never_panics(text in any::<String>()) {
        let _ = Scenario::from_toml_str(&text, "garbage");
    }

    #[test]
    fn toml_like_garbage_never_panics(text in "[\\[\\]a-z_=0-9.,\"+\\- \n#]{0,200}") {
        let _ = Scenario::from_toml_str(&text, "garbage");
    }

    #[test]
    fn edited_valid_files_never_panic_and_errors_point_inside_the_file(
        pos in 0usize..400,
        len in 0usize..8,
        insert in "[\\[\\]a-z=0-9.,\"\\-\n ]{0,8}",
    ) {
        let base = HINGED;
        let cut = pos.min(base.len());
        let end = (cut + len).min(base.len());
        let text = format!("{}{}{}", &base[..cut], insert, &base[end..]);
        if let Err(e) = Scenario::from_toml_str(&text, "edited") {
            let _ = e.to_string();
            if let Some(line) = e.line() {
                prop_assert!(line >= 1 && line <= text.lines().count().max(1) + 1, "line {} of {}", line, e);
            }
        }
    }
}

// ----- the `support` key (slp's extension) ---------------------------------------------------------

#[test]
fn support_defaults_to_uniform_and_reads_every_kind() {
    use slp_sim::scenario::SupportKind;
    let s = load(TWO_BOXES).unwrap();
    assert!(s.boxes.iter().all(|b| b.support == SupportKind::Uniform));
    // Written out, the default is the file without the key: a scenario's text, and the report
    // that embeds it, are what they were before the key existed.
    assert!(!toml::to_string(&s).unwrap().contains("support"));
    for (value, kind) in [
        ("uniform", SupportKind::Uniform),
        ("corners", SupportKind::Corners),
        ("ring", SupportKind::Ring),
        ("random:0", SupportKind::Random { seed: 0 }),
        (
            "random:18446744073709551615",
            SupportKind::Random { seed: u64::MAX },
        ),
    ] {
        // After box 1's goal (line 15).
        let text = append(TWO_BOXES, &format!("support = \"{value}\"\n"));
        let s = load(&text).unwrap_or_else(|e| panic!("{value}: {e}"));
        assert_eq!(s.boxes[0].support, SupportKind::Uniform);
        assert_eq!(s.boxes[1].support, kind, "{value}");
        let written = toml::to_string(&s).unwrap();
        assert_eq!(
            written.contains("support"),
            kind != SupportKind::Uniform,
            "{written}"
        );
        assert_eq!(load(&written).unwrap(), s, "{written}");
    }
}

#[test]
fn a_bad_support_is_refused_naming_the_box_and_the_key() {
    // Box 0's support, in place of its goal's line neighbour: line 10 is box 1's header, so put
    // the key on a line of its own after box 0's goal (line 9).
    let with = |v: &str| {
        let mut lines: Vec<String> = TWO_BOXES.lines().map(str::to_owned).collect();
        lines.insert(9, format!("support = {v}"));
        lines.join("\n") + "\n"
    };
    let expected = "expected \"uniform\" (the default), \"corners\", \"ring\" or \"random:SEED\"";
    for bad in ["\"edges\"", "\"Corners\"", "\"random\"", "\"\""] {
        let err = assert_rejected(&with(bad), "box[0].support", 10, expected);
        assert!(err.to_string().contains(bad), "{err}");
    }
    let err = assert_rejected(&with("\"random:-3\""), "box[0].support", 10, "`-3`");
    assert_eq!(
        err.to_string(),
        "bad-scenario, line 10: `box[0].support`: \"random:-3\": the seed `-3` is not a whole number from 0 to 18446744073709551615"
    );
    assert_rejected(&with("\"random:1.5\""), "box[0].support", 10, "`1.5`");
    // Not a string at all: the deserializer's message, still at the key.
    assert_rejected(&with("4"), "box[0].support", 10, "string");
    assert_rejected(&with("{ random = 3 }"), "box[0].support", 10, "string");
    // A misspelt key is unknown, and the message lists `support` among the allowed ones.
    let err = assert_rejected(
        &append(TWO_BOXES, "suport = \"ring\"\n"),
        "box[1].suport",
        16,
        "unknown key",
    );
    assert!(err.to_string().contains("`support`"), "{err}");
}
