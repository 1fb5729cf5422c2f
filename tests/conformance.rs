//! The `hal::Arm` conformance suite: written once, generic over the trait, stamped out for every
//! backend. A backend is done when this suite passes for it. Today: the rapier simulator (bare and
//! behind `Limited`). The LWA3 driver on the emulated bus joins when it exists.
#![allow(clippy::unwrap_used)]

use slp_control::RobotModel;
use slp_control::ik::{IkConfig, IkSolver, IkTarget};
use slp_control::kinematics::Kinematics;
use slp_hal::{Arm, ArmCommand, ArmState, Error, ErrorKind, JointVec, Limited};
use slp_sim::scenario::Scenario;
use slp_sim::{SimArm, SimConfig};

mod common;

/// A safe start configuration: the pusher 25 cm above the table in front of the base.
fn q_home(model: &RobotModel) -> JointVec {
    let ik = IkSolver::new(Kinematics::new(model), IkConfig::default());
    ik.solve_global(&IkTarget::at(nalgebra::Vector3::new(0.35, 0.0, 0.25)), None)
        .unwrap()
        .q
}

fn make_sim() -> SimArm {
    let model = RobotModel::lwa3().unwrap();
    let scenario = Scenario::builtin("one-box").unwrap();
    SimArm::build(&model, &scenario, &SimConfig::default(), &q_home(&model)).unwrap()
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
