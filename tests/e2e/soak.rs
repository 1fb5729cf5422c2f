//! `slp soak` through the binary: a one-run soak whose fault (drawn by the seed: a HAL stall
//! inside the mission) is injected and survived with its specified reaction, and bad flags
//! refused with a clear message.
#![allow(clippy::unwrap_used)]

use super::{slp, stderr};

#[test]
fn a_one_run_soak_injects_its_fault_and_the_stack_reacts_as_specified() {
    // Seed 13 draws a HAL stall for the first run; `--minutes 0.01` starts one run only.
    let o = slp(&[
        "soak",
        "--minutes",
        "0.01",
        "--seed",
        "13",
        "--boxes",
        "1",
        "--json",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["runs"], 1, "{r:#}");
    let run = &r["per_run"][0];
    assert_eq!(run["kind"], "hal-stall", "{r:#}");
    // The stall came inside the mission: after the calibration, before the run's end.
    let fault = run["fault"].as_str().unwrap();
    let at_s: f64 = fault.trim_start_matches("hal-stall:").parse().unwrap();
    let sim_s = run["sim_time_s"].as_f64().unwrap();
    assert!(at_s <= sim_s, "{fault} after the run's end at {sim_s} s");
    // Injected, and the specified reaction: the arm halted, the run stopped with exit 3.
    assert_eq!(run["injected"], true, "{r:#}");
    assert_eq!(run["verdict"], "survived", "{r:#}");
    assert_eq!(run["exit"], 3, "{r:#}");
    assert_eq!(run["panicked"], false);
    assert_eq!(run["stuck"], false);
    for (key, want) in [
        ("faults_injected", 1),
        ("faults_survived", 1),
        ("faults_not_injected", 0),
        ("failures", 0),
        ("panics", 0),
        ("stuck", 0),
    ] {
        assert_eq!(r[key], want, "{key}: {r:#}");
    }
    assert_eq!(r["by_kind"]["hal-stall"]["survived"], 1, "{r:#}");
}

#[test]
fn bad_soak_flags_get_a_clear_error() {
    for (args, needle) in [
        (&["--minutes", "0"][..], "--minutes must be in (0, 1440]"),
        (&["--minutes", "nan"][..], "--minutes must be in (0, 1440]"),
        (
            &["--minutes", "ten"][..],
            "invalid value 'ten' for '--minutes",
        ),
        (
            &["--run-timeout-s", "0"][..],
            "--run-timeout-s must be at least 1",
        ),
        (&["--boxes", "0"][..], "for '--boxes"),
        (&["--seed", "x"][..], "invalid value 'x' for '--seed"),
    ] {
        let mut a = vec!["soak"];
        a.extend_from_slice(args);
        let o = slp(&a);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        let e = stderr(&o);
        assert!(e.contains(needle), "{args:?}: {e}");
        assert!(o.stdout.is_empty(), "{args:?}");
    }
}
