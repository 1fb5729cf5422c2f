//! `slp perceive` end to end in the simulator: calibration by moving the pusher with the real
//! control stack, capture, identification, 3D fit; every built-in scenario within the issue's
//! targets against the simulator's truth; a saved calibration replayed on the saved frame.
#![allow(missing_docs, clippy::unwrap_used)]

use slp::cli::perceive::{PerceiveArgs, in_simulator};
use slp_sim::scenario::Scenario;

fn args(dir: &std::path::Path, name: &str) -> PerceiveArgs {
    PerceiveArgs {
        scenario: name.to_owned(),
        json: true,
        image: Some(dir.join(format!("{name}-overlay.png"))),
        save_frame: Some(dir.join(format!("{name}.png"))),
        save_calibration: Some(dir.join(format!("{name}.json"))),
        from_image: None,
        camera: None,
        camera_folder: None,
        frames: None,
        calibration: None,
    }
}

#[test]
fn builtin_scenarios_within_targets() {
    let dir = std::env::temp_dir().join(format!("slp-perceive-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for name in Scenario::builtin_names() {
        let s = Scenario::builtin(name).unwrap();
        let a = args(&dir, name);
        let r = in_simulator(&a, &s).unwrap();
        println!("{}", serde_json::to_string(&r.calibration).unwrap());
        for b in &r.boxes {
            println!(
                "{name} box {} (truth {:?}): error {:.2} mm, {:.3} deg, size {:.2} mm, height {:.1} mm ({:?}); plane map {:.2} mm",
                b.id,
                b.truth_index,
                b.error_m.unwrap() * 1e3,
                b.error_rad.unwrap().to_degrees(),
                b.size_error_m.unwrap() * 1e3,
                b.height.unwrap() * 1e3,
                b.height_observed,
                b.plane_error_m.unwrap() * 1e3
            );
        }
        assert!(
            r.unreachable_points.is_empty(),
            "{:?}",
            r.unreachable_points
        );
        assert_eq!(r.boxes.len(), s.boxes.len(), "{name}: {:?}", r.rejections);
        assert_eq!(r.within_targets, Some(true), "{name}");
        assert!(r.calibration.affine_corner_error_m.is_some());
        // The saved frame and calibration give the same boxes through --from-image.
        let replay = PerceiveArgs {
            from_image: a.save_frame.clone(),
            calibration: a.save_calibration.clone(),
            image: None,
            save_frame: None,
            save_calibration: None,
            ..a.clone()
        };
        assert_eq!(
            slp::cli::perceive::run(&replay),
            std::process::ExitCode::SUCCESS
        );
        // A folder of that frame twice, through one kept identifier: the same boxes both times.
        let folder = dir.join(format!("{name}-folder"));
        std::fs::create_dir_all(&folder).unwrap();
        for k in 0..2 {
            std::fs::copy(
                a.save_frame.as_ref().unwrap(),
                folder.join(format!("f{k}.png")),
            )
            .unwrap();
        }
        let o = super::slp(&[
            "perceive",
            "--json",
            "--camera-folder",
            folder.to_str().unwrap(),
            "--calibration",
            a.save_calibration.as_ref().unwrap().to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let frames: Vec<serde_json::Value> = String::from_utf8_lossy(&o.stdout)
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(frames.len(), 2);
        assert_eq!(
            frames[0]["boxes"].as_array().map(Vec::len),
            Some(s.boxes.len()),
            "{name}: {}",
            frames[0]
        );
        assert_eq!(frames[0]["boxes"], frames[1]["boxes"], "{name}");
        // A truncated image and an image of another size than the calibration's are bad input
        // (exit 2).
        let png = std::fs::read(a.save_frame.as_ref().unwrap()).unwrap();
        let cut = dir.join(format!("{name}-cut.png"));
        std::fs::write(&cut, &png[..png.len() / 2]).unwrap();
        let bad = PerceiveArgs {
            from_image: Some(cut),
            ..replay.clone()
        };
        assert_eq!(
            slp::cli::perceive::run(&bad),
            std::process::ExitCode::from(2)
        );
        let small = dir.join(format!("{name}-small.png"));
        image::GrayImage::new(320, 240).save(&small).unwrap();
        let bad = PerceiveArgs {
            from_image: Some(small),
            ..replay.clone()
        };
        assert_eq!(
            slp::cli::perceive::run(&bad),
            std::process::ExitCode::from(2)
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A box taller than the lowest calibration plane's clearance (7 cm, under the pusher of
/// radius 15 mm at the plane's 8 cm) standing below a calibration point: the sweep passes over
/// it, so it is seen where it was put. Before the plane followed the tallest box, the sweep
/// carried it 3.6 cm away.
#[test]
fn the_calibration_sweep_passes_over_a_tall_box() {
    let dir = std::env::temp_dir().join(format!("slp-perceive-tall-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let s = Scenario::from_toml_str(
        "name = \"tall-under-calibration\"\nseed = 1\n[table]\ncenter = [0.45, 0.0]\n\
         size = [0.50, 0.70]\n[[box]]\nsize = [0.06, 0.05, 0.07]\nmass = 0.3\nfriction = 0.4\n\
         start = [0.45, 0.22, 0.0]\ngoal = [0.45, 0.22, 0.0]\n",
        "tall",
    )
    .unwrap();
    let r = in_simulator(&args(&dir, "tall"), &s).unwrap();
    assert!(r.calibration.plane_z_m > 0.09, "{:?}", r.calibration);
    let b = &r.boxes[0];
    let moved = (b.x - 0.45).hypot(b.y - 0.22);
    assert!(
        moved < 0.002,
        "the box is seen {:.1} mm from where it stood",
        moved * 1e3
    );
    let _ = std::fs::remove_dir_all(&dir);
}
