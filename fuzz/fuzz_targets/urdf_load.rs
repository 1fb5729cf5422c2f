//! Robot descriptions come from users (`RobotModel::from_urdf_file`: an edited
//! `assets/lwa3.urdf`, another arm's): any text must load to a validated model or a
//! `ModelError` whose message renders, never a panic. What loads is what the loader promises:
//! seven revolute joints with finite limits (lower < upper, positive velocity and effort), unit
//! axes and finite frames, a pusher (and its stem, if any) of positive finite size at a finite
//! frame; and the kinematics built from it give a finite pusher position and yaw anywhere inside
//! the joint limits.
#![no_main]

use libfuzzer_sys::fuzz_target;
use slp_control::RobotModel;
use slp_control::kinematics::Kinematics;
use slp_hal::JointVec;

fn finite_iso(t: &nalgebra::Isometry3<f64>) -> bool {
    t.translation.vector.iter().all(|v| v.is_finite())
        && t.rotation.coords.iter().all(|v| v.is_finite())
}

fuzz_target!(|data: &[u8]| {
    // The loader reads files as UTF-8 (`read_to_string`): other bytes never reach the parser.
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let model = match RobotModel::from_urdf_str(text) {
        Ok(m) => m,
        Err(e) => {
            assert!(!e.to_string().is_empty());
            return;
        }
    };
    let l = &model.limits;
    for i in 0..7 {
        assert!(l.pos_min_rad[i].is_finite() && l.pos_max_rad[i].is_finite());
        assert!(l.pos_min_rad[i] < l.pos_max_rad[i], "joint {i}: {l:?}");
        assert!(l.vel_max_rad_s[i].is_finite() && l.vel_max_rad_s[i] > 0.0);
        assert!(l.effort_max_nm[i].is_finite() && l.effort_max_nm[i] > 0.0);
        let j = &model.joints[i];
        assert!(
            (j.axis.norm() - 1.0).abs() < 1e-9,
            "joint {i} axis {:?}",
            j.axis
        );
        assert!(finite_iso(&j.t_parent_joint), "joint {i} origin");
    }
    let p = &model.pusher;
    assert!(
        p.radius_m.is_finite() && p.radius_m > 0.0,
        "pusher {}",
        p.radius_m
    );
    assert!(finite_iso(&p.t_flange_pusher));
    if let Some(stem) = &p.stem {
        assert!(stem.radius_m.is_finite() && stem.radius_m > 0.0, "{stem:?}");
        assert!(stem.length_m.is_finite() && stem.length_m > 0.0, "{stem:?}");
        assert!(finite_iso(&stem.t_pusher_stem), "{stem:?}");
    }
    let kin = Kinematics::new(&model);
    // The limits' middle and both ends.
    for s in [0.5, 0.0, 1.0] {
        // As a blend, which cannot overflow for limits near f64's range.
        let q: JointVec = l.pos_min_rad * (1.0 - s) + l.pos_max_rad * s;
        let pos = kin.pusher_position(&q);
        assert!(
            pos.iter().all(|v| v.is_finite()),
            "pusher at {pos:?} for q = {q:?}"
        );
        assert!(kin.tool_yaw_rad(&q).is_finite());
    }
});
