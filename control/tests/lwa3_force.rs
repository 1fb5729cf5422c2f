//! The push force from the LWA3 driver's motor currents: the emulated modules are loaded with
//! the joint torques of gravity plus a known force at the pusher (`g(q) + J^T F`, converted to
//! currents by the bundled motor constants, friction included), the driver reads the currents
//! round robin and reports joint torques, and the force estimator recovers `F` from them. With
//! no current reads the effort is NaN and no force reaches the averager: the learner then works
//! from poses alone.
#![allow(clippy::unwrap_used)]

use nalgebra::{Vector2, Vector3};
use slp_control::{
    Dynamics, ForceEstimator, ForceEstimatorConfig, IkConfig, IkSolver, IkTarget, Kinematics,
    PushForceAverager, RobotModel,
};
use slp_hal::lwa3::{EmulatedBus, EmulatedPacing, EmulatorConfig, Lwa3, Lwa3Config, MotorTable};
use slp_hal::{Arm, ArmCommand, ArmState, JointVec, SimClock};

const RATE_HZ: f64 = 250.0;

struct Rig {
    arm: Lwa3<EmulatedBus<SimClock>>,
    dynamics: Dynamics,
    motors: MotorTable,
}

fn rig(current_reads: u8) -> Rig {
    let model = RobotModel::lwa3().unwrap();
    let ik = IkSolver::new(Kinematics::new(&model), IkConfig::default());
    let q0 = ik
        .solve_global(&IkTarget::at(Vector3::new(0.45, 0.05, 0.03)), None)
        .unwrap()
        .q;
    let mut cfg = Lwa3Config::new(model.joint_names(), model.limits);
    cfg.control_rate_hz = RATE_HZ;
    cfg.current_reads_per_cycle = current_reads;
    let bus = EmulatedBus::new(
        EmulatorConfig::lwa3(&model.limits, &q0),
        SimClock::new(),
        EmulatedPacing::Lockstep {
            period_ns: (1e9 / RATE_HZ) as u64,
        },
    );
    let mut arm = Lwa3::new(bus, cfg).unwrap();
    arm.configure().unwrap();
    arm.activate().unwrap();
    Rig {
        arm,
        dynamics: Dynamics::new(&model),
        motors: MotorTable::bundled().unwrap(),
    }
}

impl Rig {
    /// Loads the emulated joints with gravity plus `f` at the pusher, at the emulated positions.
    fn load(&mut self, f: &Vector3<f64>) {
        let emu = self.arm.bus().emulator();
        let q = JointVec::from_fn(|i, _| emu.module(i as u8 + 1).unwrap().q_rad);
        let j = self.dynamics.kinematics().position_jacobian(&q);
        let tau = self.dynamics.gravity_torques(&q) + j.transpose() * f;
        assert!(
            self.arm
                .bus_mut()
                .emulator_mut()
                .set_joint_torques(&tau, &self.motors)
        );
    }

    fn cycle(&mut self, qd: &JointVec, f: &Vector3<f64>, st: &mut ArmState) {
        self.load(f);
        self.arm.write(&ArmCommand::velocity(*qd)).unwrap();
        self.arm.read(st).unwrap();
    }
}

#[test]
fn the_force_at_the_pusher_is_recovered_from_the_emulated_currents() {
    let f = Vector3::new(4.0, -1.5, 0.0);
    let mut r = rig(1);
    let est = ForceEstimator::new(r.dynamics.clone(), ForceEstimatorConfig::default());
    let mut st = ArmState::default();
    // At rest: every joint refreshed after seven cycles.
    for _ in 0..7 {
        r.cycle(&JointVec::zeros(), &f, &mut st);
    }
    let e = est.estimate(&st);
    assert!((e.force_n - f).norm() < 1e-3, "{:?} vs {f:?}", e.force_n);
    // A slow motion of every joint (outside the friction dead band): the estimator's mean over
    // it stays within 2 % of the force, the currents being up to seven cycles old.
    let qd = JointVec::from_column_slice(&[0.04, -0.03, 0.05, 0.03, -0.04, 0.05, 0.03]);
    let mut avg = PushForceAverager::new(Vector2::new(f.x, f.y), 0.5);
    for _ in 0..250 {
        r.cycle(&qd, &f, &mut st);
        avg.add_state(&est, &st);
    }
    assert_eq!(avg.count(), 250);
    let mean = avg.mean_force_n().unwrap();
    let want = f.x.hypot(f.y);
    assert!(
        (mean - want).abs() < 0.02 * want,
        "mean {mean} N vs {want} N"
    );
}

#[test]
fn with_no_current_reads_no_force_reaches_the_averager() {
    let f = Vector3::new(4.0, 0.0, 0.0);
    let mut r = rig(0);
    let est = ForceEstimator::new(r.dynamics.clone(), ForceEstimatorConfig::default());
    let mut avg = PushForceAverager::new(Vector2::new(1.0, 0.0), 0.1);
    let mut st = ArmState::default();
    for _ in 0..50 {
        r.cycle(&JointVec::zeros(), &f, &mut st);
        avg.add_state(&est, &st);
    }
    assert!(st.effort_nm.iter().all(|v| v.is_nan()));
    assert_eq!(avg.count(), 0);
    assert_eq!(avg.mean_force_n(), None);
}
