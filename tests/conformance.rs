//! The `hal::Arm` conformance suite: written once, generic over the trait, stamped out for every
//! backend. A backend is done when this suite passes for it. Today: the rapier simulator (bare and
//! behind `Limited`). The LWA3 driver on the emulated bus joins when it exists.
#![allow(clippy::unwrap_used)]

use slp_control::RobotModel;
use slp_control::ik::{IkConfig, IkSolver, IkTarget};
use slp_control::kinematics::Kinematics;
use slp_hal::{
    Arm, ArmCommand, ArmState, CommandMode, Error, ErrorKind, JointVec, Lifecycle, Limited,
    N_JOINTS,
};
use slp_sim::scenario::Scenario;
use slp_sim::{SimArm, SimConfig};

/// A safe start configuration: the pusher 25 cm above the table in front of the base.
fn q_home(model: &RobotModel) -> JointVec {
    let ik = IkSolver::new(Kinematics::new(model), IkConfig::default());
    ik.solve_global(&IkTarget::at(nalgebra::Vector3::new(0.35, 0.0, 0.25)), None)
        .unwrap()
        .q
}

fn cycles<A: Arm>(arm: &mut A, cmd: &ArmCommand, n: usize, state: &mut ArmState) {
    for _ in 0..n {
        arm.read(state).unwrap();
        arm.write(cmd).unwrap();
    }
    arm.read(state).unwrap();
}

fn info_is_sane<A: Arm>(arm: &A) {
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

fn lifecycle_is_enforced<A: Arm>(mut arm: A) {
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

fn holds_still_and_stamps_advance<A: Arm>(mut arm: A) {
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

fn tracks_velocity_commands<A: Arm>(mut arm: A) {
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

fn refuses_position_mode_unless_declared<A: Arm>(mut arm: A) {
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

fn make_sim() -> SimArm {
    let model = RobotModel::lwa3().unwrap();
    let scenario = Scenario::builtin("one-box").unwrap();
    SimArm::build(&model, &scenario, &SimConfig::default(), &q_home(&model)).unwrap()
}

macro_rules! conformance {
    ($module:ident, $make:expr) => {
        mod $module {
            use super::*;
            #[test]
            fn info_is_sane() {
                super::info_is_sane(&$make);
            }
            #[test]
            fn lifecycle_is_enforced() {
                super::lifecycle_is_enforced($make);
            }
            #[test]
            fn holds_still_and_stamps_advance() {
                super::holds_still_and_stamps_advance($make);
            }
            #[test]
            fn tracks_velocity_commands() {
                super::tracks_velocity_commands($make);
            }
            #[test]
            fn refuses_position_mode_unless_declared() {
                super::refuses_position_mode_unless_declared($make);
            }
        }
    };
}

conformance!(sim, make_sim());
conformance!(limited_sim, Limited::new(make_sim()));

#[test]
fn limited_sim_stops_on_nan_and_keeps_joints_inside_limits() {
    let mut arm = Limited::new(make_sim());
    arm.configure().unwrap();
    arm.activate().unwrap();
    let mut st = ArmState::default();
    arm.read(&mut st).unwrap();
    let mut qd = JointVec::zeros();
    qd[0] = f64::NAN;
    let e = arm.write(&ArmCommand::velocity(qd)).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::NotANumber);
    // Drive joint 1 (index 0) at full speed into its limit: it must stop at it.
    let limits = arm.info().limits;
    let mut qd = JointVec::zeros();
    qd[0] = 10.0;
    for _ in 0..3000 {
        arm.read(&mut st).unwrap();
        arm.write(&ArmCommand::velocity(qd)).unwrap();
        assert!(
            st.q_rad[0] <= limits.pos_max_rad[0] + 2e-3,
            "joint 1 at {}",
            st.q_rad[0]
        );
    }
    assert!(arm.clamp_count() > 0);
    assert!(
        st.q_rad[0] > limits.pos_max_rad[0] - 0.01,
        "joint 1 should end at its limit, at {}",
        st.q_rad[0]
    );
}
