//! The `hal::Arm` conformance suite, written once and generic over the trait. Each backend's
//! test file stamps it out with `conformance!(module_name, expression_making_a_fresh_arm)`.
//! A backend is done when the whole suite passes for it.
#![allow(clippy::unwrap_used, dead_code)]

use slp_hal::{
    Arm, ArmCommand, ArmState, CommandMode, Error, ErrorKind, JointVec, Lifecycle, N_JOINTS,
};

pub fn cycles<A: Arm>(arm: &mut A, cmd: &ArmCommand, n: usize, state: &mut ArmState) {
    for _ in 0..n {
        arm.read(state).unwrap();
        arm.write(cmd).unwrap();
    }
    arm.read(state).unwrap();
}

pub fn info_is_sane<A: Arm>(arm: &A) {
    let info = arm.info();
    assert!(info.joint_names.iter().all(|n| !n.is_empty()));
    assert!(info.control_rate_hz > 0.0 && info.control_rate_hz.is_finite());
    assert!(
        info.command_modes.velocity,
        "every slp arm accepts velocity commands"
    );
    for i in 0..N_JOINTS {
        assert!(info.limits.pos_min_rad[i] < info.limits.pos_max_rad[i]);
        assert!(info.limits.vel_max_rad_s[i] > 0.0);
    }
}

pub fn lifecycle_is_enforced<A: Arm>(mut arm: A) {
    assert_eq!(arm.lifecycle(), Lifecycle::Unconfigured);
    let e = arm.write(&ArmCommand::stop()).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::InvalidState, "{e}");
    assert!(
        arm.activate().is_err(),
        "activate before configure must fail"
    );
    arm.configure().unwrap();
    assert_eq!(arm.lifecycle(), Lifecycle::Inactive);
    let mut st = ArmState::default();
    arm.read(&mut st).unwrap();
    assert_eq!(
        arm.write(&ArmCommand::stop()).unwrap_err().kind(),
        ErrorKind::InvalidState
    );
    arm.activate().unwrap();
    assert_eq!(arm.lifecycle(), Lifecycle::Active);
    arm.write(&ArmCommand::stop()).unwrap();
    arm.halt().unwrap();
    assert_eq!(arm.lifecycle(), Lifecycle::Halted);
    let e = arm.write(&ArmCommand::stop()).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Halted, "{e}");
    // Out of a halt only through configure, like the modules after HALT until RESET.
    arm.configure().unwrap();
    arm.activate().unwrap();
    arm.write(&ArmCommand::stop()).unwrap();
    arm.deactivate().unwrap();
    assert_eq!(arm.lifecycle(), Lifecycle::Inactive);
}

pub fn holds_still_and_stamps_advance<A: Arm>(mut arm: A) {
    arm.configure().unwrap();
    arm.activate().unwrap();
    let mut st = ArmState::default();
    arm.read(&mut st).unwrap();
    let q0 = st.q_rad;
    let mut last = st.stamp_ns;
    for _ in 0..1000 {
        arm.write(&ArmCommand::stop()).unwrap();
        arm.read(&mut st).unwrap();
        assert!(
            st.stamp_ns > last,
            "stamps must advance: {} then {}",
            last,
            st.stamp_ns
        );
        last = st.stamp_ns;
    }
    let drift = (st.q_rad - q0).amax();
    assert!(
        drift < 1e-3,
        "a stopped arm drifted {drift} rad in 1000 cycles"
    );
}

pub fn tracks_velocity_commands<A: Arm>(mut arm: A) {
    arm.configure().unwrap();
    arm.activate().unwrap();
    let rate = arm.info().control_rate_hz;
    let n = (0.1 * rate) as usize;
    let mut st = ArmState::default();
    for j in 0..N_JOINTS {
        let mut qd = JointVec::zeros();
        qd[j] = if j % 2 == 0 { 0.3 } else { -0.3 };
        cycles(&mut arm, &ArmCommand::velocity(qd), n, &mut st);
        let err = (st.qd_rad_s[j] - qd[j]).abs();
        assert!(
            err < 0.015,
            "joint {j}: measured {} rad/s for {} commanded",
            st.qd_rad_s[j],
            qd[j]
        );
        cycles(&mut arm, &ArmCommand::stop(), n, &mut st);
        assert!(
            st.qd_rad_s.amax() < 0.02,
            "joint {j} did not stop: {:?}",
            st.qd_rad_s
        );
    }
}

pub fn refuses_position_mode_unless_declared<A: Arm>(mut arm: A) {
    if arm.info().command_modes.position {
        return;
    }
    arm.configure().unwrap();
    arm.activate().unwrap();
    let cmd = ArmCommand {
        mode: CommandMode::Position,
        q_rad: JointVec::zeros(),
        qd_rad_s: JointVec::zeros(),
    };
    assert!(arm.write(&cmd).is_err());
}

/// Stamps the suite out for one backend.
#[macro_export]
macro_rules! conformance {
    ($module:ident, $make:expr) => {
        mod $module {
            use super::*;
            #[test]
            fn info_is_sane() {
                $crate::common::conformance::info_is_sane(&$make);
            }
            #[test]
            fn lifecycle_is_enforced() {
                $crate::common::conformance::lifecycle_is_enforced($make);
            }
            #[test]
            fn holds_still_and_stamps_advance() {
                $crate::common::conformance::holds_still_and_stamps_advance($make);
            }
            #[test]
            fn tracks_velocity_commands() {
                $crate::common::conformance::tracks_velocity_commands($make);
            }
            #[test]
            fn refuses_position_mode_unless_declared() {
                $crate::common::conformance::refuses_position_mode_unless_declared($make);
            }
        }
    };
}
