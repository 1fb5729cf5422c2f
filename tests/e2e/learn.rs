//! `slp learn` through the binary: the arm pushes one box with the full stack, the camera
//! observes after each push, and the report carries one record per push whose prediction used
//! only the earlier pushes; bad flags are refused with exit status 2.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use super::slp;

/// The JSON report of a `slp learn --json` run that must have succeeded.
fn succeeded(o: &std::process::Output) -> serde_json::Value {
    assert!(
        o.status.success(),
        "{:?}: {}",
        o.status,
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&o.stdout).unwrap()
}

#[test]
fn three_pushes_learn_c_and_report_each_prediction() {
    let dir = std::env::temp_dir().join(format!("slp-learn-{}", std::process::id()));
    let o = slp(&[
        "learn",
        "--json",
        "--pushes",
        "3",
        "--box",
        "2",
        "--report",
        dir.to_str().unwrap(),
    ]);
    let v = succeeded(&o);
    assert_eq!(v["box"], 2);
    let pushes = v["pushes"].as_array().unwrap();
    assert_eq!(pushes.len(), 3);
    for (k, p) in pushes.iter().enumerate() {
        assert_eq!(p["push"], k + 1);
        let c = p["c"].as_f64().unwrap();
        assert!(c > 0.005 && c < 0.1, "c {c}");
        let e = p["prediction_error_m"].as_f64().unwrap();
        // A 5 cm push: a model that predicts nothing would be 50 mm off.
        assert!(e.is_finite() && e < 0.02, "push {}: {e} m", k + 1);
        assert!(p["prediction_error_rad"].as_f64().unwrap().is_finite());
        assert!(p["c_std"].as_f64().unwrap() > 0.0);
    }
    // The learned c lands near the Coulomb-equivalent c of the simulator's box.
    let c_true = v["truth"]["coulomb_equivalent_c_m"].as_f64().unwrap();
    let c_last = pushes[2]["c"].as_f64().unwrap();
    assert!(
        (c_last - c_true).abs() < 0.25 * c_true,
        "learned c {c_last} vs Coulomb-equivalent {c_true}"
    );
    // Edges vary between pushes.
    let edges: std::collections::HashSet<String> = v["executed"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["edge"].to_string())
        .collect();
    assert!(edges.len() >= 2, "{edges:?}");
    assert!(std::fs::metadata(dir.join("learning.png")).unwrap().len() > 1000);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Pushes 3 to 6 of `v`'s report: the median of their position errors, m.
fn median_from_third(v: &serde_json::Value) -> f64 {
    let mut e: Vec<f64> = v["pushes"].as_array().unwrap()[2..]
        .iter()
        .map(|p| p["prediction_error_m"].as_f64().unwrap())
        .collect();
    e.sort_by(f64::total_cmp);
    0.5 * (e[1] + e[2])
}

/// The friction estimator through the whole stack (camera, control, the arm's path), told
/// nothing of the simulator: from the third push on its median prediction error is within 2 mm
/// and below the viscous RLS's on the same pushes. Measured (box 2 of three-boxes, six pushes):
/// friction 0.6, 6.6, 0.5, 0.7 mm (median 0.65); RLS 2.1, 6.9, 0.7, 8.1 mm (median 4.5).
#[test]
fn the_friction_estimator_predicts_the_later_pushes_better_than_the_viscous_rls() {
    let run = |estimator: &str| {
        succeeded(&slp(&[
            "learn",
            "--json",
            "--pushes",
            "6",
            "--box",
            "2",
            "--estimator",
            estimator,
        ]))
    };
    let (friction, rls) = std::thread::scope(|s| {
        let rls = s.spawn(|| run("rls"));
        (run("friction"), rls.join().unwrap())
    });
    assert_eq!(friction["estimator"], "friction");
    assert_eq!(friction["pushes"].as_array().unwrap().len(), 6);
    // The same faces and offsets in turn (each model's own pusher path follows the turn it
    // predicts, so the boxes' paths differ).
    let faces = |v: &serde_json::Value| -> Vec<(String, String)> {
        v["executed"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| (p["edge"].to_string(), p["offset_m"].to_string()))
            .collect()
    };
    assert_eq!(faces(&friction), faces(&rls));
    for p in friction["pushes"].as_array().unwrap() {
        let c = p["c"].as_f64().unwrap();
        assert!(c > 0.005 && c < 0.1, "c {c}");
        assert!(p["c_std"].as_f64().unwrap() > 0.0);
    }
    let (f, r) = (median_from_third(&friction), median_from_third(&rls));
    assert!(
        f <= 2e-3 && f < r,
        "median from the third push: friction {f} m, rls {r} m"
    );
}

#[test]
fn bad_flags_are_refused() {
    let o = slp(&["learn", "--box", "9"]);
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("--box 9") && e.contains("boxes 0 to 2"), "{e}");
    let o = slp(&["learn", "--pushes", "0"]);
    assert_eq!(o.status.code(), Some(2));
    let o = slp(&["learn", "--estimator", "magic"]);
    assert_eq!(o.status.code(), Some(2));
    let o = slp(&["learn", "--scenario", "/no/such/file.toml"]);
    assert_eq!(o.status.code(), Some(2));
}
