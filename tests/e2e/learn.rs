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

/// The load-shifted Coulomb estimator through the whole stack (camera, control, the arm's
/// path): it learns the box's friction, and from the third push on predicts each push within
/// the 3 mm and 2 degrees. Measured (box 2 of three-boxes, friction 0.25): errors
/// 1.3/0.9, 0.6/0.1, 0.0/0.1, 0.1/0.1, 0.6/0.6 mm/deg, friction 0.264, 0.250, 0.252, 0.250,
/// 0.250; the viscous RLS on the same pushes 2.9/1.8, 8.0/4.1, 2.1/0.2, 6.9/1.2, 0.8/0.7.
#[test]
fn the_load_shift_estimator_learns_the_friction_and_predicts_within_3_mm_and_2_degrees() {
    let o = slp(&[
        "learn",
        "--json",
        "--pushes",
        "5",
        "--box",
        "2",
        "--estimator",
        "load-shift",
    ]);
    let v = succeeded(&o);
    assert_eq!(v["estimator"], "load-shift");
    let pushes = v["pushes"].as_array().unwrap();
    assert_eq!(pushes.len(), 5);
    let mu_true = v["truth"]["friction"].as_f64().unwrap();
    for (k, p) in pushes.iter().enumerate() {
        assert!(p["alpha1"].is_null() && p["alpha2"].is_null(), "{p}");
        let c = p["c"].as_f64().unwrap();
        assert!(c > 0.005 && c < 0.1, "c {c}");
        assert!(p["mu_log_std"].as_f64().unwrap() > 0.0);
        let (e_m, e_rad) = (
            p["prediction_error_m"].as_f64().unwrap(),
            p["prediction_error_rad"].as_f64().unwrap(),
        );
        if k >= 2 {
            assert!(
                e_m <= 3e-3 && e_rad <= 2f64.to_radians(),
                "push {}: {:.1} mm {:.1} deg",
                k + 1,
                e_m * 1e3,
                e_rad.to_degrees()
            );
        }
    }
    let mu = pushes[4]["mu"].as_f64().unwrap();
    assert!(
        (mu - mu_true).abs() < 0.1 * mu_true,
        "learned {mu}, true {mu_true}"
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
