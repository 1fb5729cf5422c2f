//! `slp survey` through the binary: a survey of two generated one-box tables, two at a time,
//! whose rows and summary agree; a run past its timeout classed `timeout`; and bad input
//! refused with exit status 2 and a message naming the problem.
#![allow(clippy::unwrap_used)]

#[path = "common/bin.rs"]
mod bin;
use bin::{slp, stderr};

use std::path::{Path, PathBuf};

/// A fresh directory of this test's own.
fn scratch(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("slp-survey-test-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn a_survey_of_two_generated_tables_gives_a_row_each_and_a_summary_that_adds_up() {
    let out = scratch("gen");
    let o = slp(&[
        "survey",
        "--gen",
        "--seed",
        "2",
        "--count",
        "2",
        "--boxes",
        "1",
        "--jobs",
        "2",
        "--json",
        "--out",
        s(&out),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let rows = r["rows"].as_array().unwrap();
    let names: Vec<&str> = rows
        .iter()
        .map(|x| x["scenario"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["gen-2-0", "gen-2-1"], "{r:#}");
    for row in rows {
        assert_eq!(row["boxes"], 1, "{row:#}");
        let class = row["class"].as_str().unwrap();
        assert_eq!(
            row["success"].as_bool().unwrap(),
            class == "solved",
            "{row:#}"
        );
        // Both ran to a report: a mission of one box on a generated table ends on its own.
        let pushes = row["pushes"].as_u64().unwrap();
        assert_eq!(row["pushes_per_box"].as_f64().unwrap(), pushes as f64);
        assert!(row["wall_time_s"].as_f64().unwrap() > 0.0);
    }
    let sum = &r["summary"];
    let solved = rows.iter().filter(|x| x["success"] == true).count();
    assert_eq!(sum["runs"], 2);
    assert_eq!(sum["solved"].as_u64().unwrap() as usize, solved);
    let failed: u64 = sum["failures"]
        .as_object()
        .unwrap()
        .values()
        .map(|v| v.as_u64().unwrap())
        .sum();
    assert_eq!(failed as usize + solved, 2, "{sum:#}");
    assert_eq!(sum["by_boxes"][0]["boxes"], 1);
    assert_eq!(sum["by_boxes"][0]["runs"], 2);
    assert_eq!(sum["wall_time_s"]["n"], 2);
    if solved > 0 {
        assert_eq!(
            sum["pushes_per_box"]["n"].as_u64().unwrap() as usize,
            solved
        );
    }
    // What --out keeps: the scenarios, each run's report and stderr, the summary.
    for f in [
        "scenarios/gen-2-0.toml",
        "scenarios/gen-2-1.toml",
        "runs/gen-2-0.json",
        "runs/gen-2-0.err",
        "runs/gen-2-1.json",
        "runs/gen-2-1.err",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let kept: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("survey.json")).unwrap()).unwrap();
    assert_eq!(kept, r);
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("runs/gen-2-0.json")).unwrap())
            .unwrap();
    assert_eq!(report["scenario"], "gen-2-0");
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_run_past_its_timeout_is_stopped_and_classed_timeout() {
    let dir = scratch("timeout");
    let o = slp(&[
        "gen",
        "--count",
        "1",
        "--boxes",
        "1",
        "--seed",
        "2",
        "--out",
        s(&dir),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    // Files that are not `*.toml` are not scenarios: left alone.
    std::fs::write(dir.join("notes.txt"), "not a scenario").unwrap();
    let o = slp(&["survey", s(&dir), "--timeout-s", "0.5"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    let row = text
        .lines()
        .find(|l| l.starts_with("gen-2-0"))
        .unwrap_or_else(|| panic!("no row: {text}"));
    assert!(row.contains(" no ") && row.contains("timeout"), "{text}");
    assert!(text.contains("solved        0/1 (0 %)"), "{text}");
    assert!(text.contains("failures      timeout 1"), "{text}");
    assert!(!text.contains("notes"), "{text}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_survey_input_is_refused_with_exit_2_naming_the_problem() {
    let empty = scratch("empty");
    let no_toml = scratch("no-toml");
    std::fs::write(no_toml.join("README.md"), "not a scenario").unwrap();
    let bad_toml = scratch("bad-toml");
    std::fs::write(bad_toml.join("broken.toml"), "[table]\nsize = [0.5]\n").unwrap();
    let missing = empty.join("nowhere");
    let cases: Vec<(Vec<&str>, String)> = vec![
        (
            vec![s(&empty)],
            format!("{} holds no scenario files (*.toml)", empty.display()),
        ),
        (
            vec![s(&no_toml)],
            format!("{} holds no scenario files (*.toml)", no_toml.display()),
        ),
        (
            vec![s(&bad_toml)],
            format!("{}", bad_toml.join("broken.toml").display()),
        ),
        (
            vec![s(&missing)],
            format!("cannot read {}", missing.display()),
        ),
        (
            vec![s(&empty), "--jobs", "0"],
            "invalid value '0' for '--jobs".into(),
        ),
        (
            vec![s(&empty), "--estimator", "magic"],
            "invalid value 'magic' for '--estimator".into(),
        ),
        (
            vec![s(&empty), "--timeout-s", "0"],
            "expected a positive number of seconds".into(),
        ),
        (vec![], "<DIR>".into()),
        (vec![s(&empty), "--gen"], "cannot be used with".into()),
        (
            vec![s(&empty), "--seed", "3"],
            "--seed is a generator flag: it needs --gen".into(),
        ),
        (
            vec![s(&empty), "--wide"],
            "--wide is a generator flag: it needs --gen".into(),
        ),
        (
            vec!["--gen", "--boxes", "0"],
            "invalid value '0' for '--boxes".into(),
        ),
        (
            vec!["--gen", "--touching", "1.5"],
            "expected a fraction from 0 to 1, got `1.5`".into(),
        ),
        (
            vec![
                "--gen",
                "--touching",
                "0.5",
                "--hinges",
                "1",
                "--boxes",
                "2",
            ],
            "--touching 0.5 cannot be used with --hinges 1".into(),
        ),
        (
            vec!["--gen", "--hinges", "2", "--boxes", "1..3"],
            "--hinges 2 needs".into(),
        ),
    ];
    for (args, needle) in cases {
        let mut a = vec!["survey"];
        a.extend_from_slice(&args);
        let o = slp(&a);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(
            stderr(&o).contains(&needle),
            "{args:?}: want {needle:?} in {}",
            stderr(&o)
        );
        assert!(o.stdout.is_empty(), "{args:?}");
    }
    for d in [empty, no_toml, bad_toml] {
        let _ = std::fs::remove_dir_all(d);
    }
}
