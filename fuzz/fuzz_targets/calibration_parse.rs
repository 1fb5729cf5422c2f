//! Calibration files come from users (`slp perceive --calibration CAL.json`): any text must read
//! to a calibration or a `BadCalibration` error that names the file and renders, never a panic.
//! What reads writes back (`to_json`) to a file that reads to the same calibration, and the
//! pipeline's uses of it (the plane map at the image corners and centre, the residual, the
//! projective camera's projection) return a value, never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use slp_perception::{Calibration, PerceptionError};

fuzz_target!(|data: &[u8]| {
    // The CLI reads the file as UTF-8 (`read_to_string`): other bytes never reach the parser.
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    match Calibration::from_json(text, "fuzz.json") {
        Ok(cal) => {
            let written = cal.to_json();
            match Calibration::from_json(&written, "written.json") {
                // Compared as text: a NaN-free calibration compares equal to itself, and JSON
                // has no NaN, but the written form is the stricter check.
                Ok(back) => assert_eq!(back.to_json(), written),
                Err(e) => panic!("a calibration written back does not read: {e}\n{written}"),
            }
            let [w, h] = cal.resolution.map(f64::from);
            for uv in [[0.0, 0.0], [w, 0.0], [w, h], [0.0, h], [w / 2.0, h / 2.0]] {
                let _ = std::hint::black_box(cal.image_to_plane(uv));
            }
            let _ = std::hint::black_box(cal.residual_m());
            if let Some(p) = &cal.projective {
                let _ = std::hint::black_box(p.project([0.4, 0.0, cal.plane_z_m]));
                let _ = std::hint::black_box(p.back_project([w / 2.0, h / 2.0], cal.plane_z_m));
            }
        }
        Err(e) => {
            let msg = e.to_string();
            assert!(
                msg.contains("fuzz.json"),
                "the error does not name the file: {msg}"
            );
            assert!(matches!(e, PerceptionError::BadCalibration { .. }), "{e:?}");
        }
    }
});
