#![allow(dead_code)] // each test uses what it needs
//! A straight push through the simulator's arm, as the mission's pushes are made: the pusher
//! at push height (its radius plus 5 mm), IK-resolved velocity commands tracking a ramped
//! straight line, then pulled back and left to settle.

use nalgebra::{SMatrix, Vector3};
use slp_control::{IkConfig, IkSolver, IkTarget, Kinematics, RobotModel};
use slp_hal::{ArmState, JointVec, N_JOINTS, PlanarPose};
use slp_sim::scenario::Scenario;
use slp_sim::{Sim, SimConfig};

/// Pusher speed along the push, m/s.
pub const SPEED_M_S: f64 = 0.02;
/// Travel before the pusher meets the box, m.
pub const APPROACH_M: f64 = 0.02;

/// What a push did: the boxes' poses before and after, and the largest tilt of each box during
/// it (rad from upright).
pub struct Pushed {
    pub before: Vec<PlanarPose>,
    pub after: Vec<PlanarPose>,
    pub max_tilt_rad: Vec<f64>,
}

/// A straight push of the pusher centre from `from` along the unit `dir` for `travel_m` at
/// [`SPEED_M_S`] in the simulator configured by `cfg`.
pub fn arm_push(
    scenario: &Scenario,
    cfg: &SimConfig,
    from: [f64; 2],
    dir: [f64; 2],
    travel_m: f64,
) -> Pushed {
    let model = RobotModel::lwa3()
        .unwrap()
        .with_pusher_radius(scenario.pusher.radius_m)
        .unwrap();
    let kin = Kinematics::new(&model);
    let z = scenario.pusher.radius_m + 0.005;
    let start = Vector3::new(from[0], from[1], z);
    let ik = IkSolver::new(kin.clone(), IkConfig::default());
    let q0 = ik.solve_global(&IkTarget::at(start), None).unwrap().q;
    let mut sim = Sim::new(&model, scenario, cfg, &q0).unwrap();
    let n = scenario.boxes.len();
    let mut max_tilt_rad = vec![0.0_f64; n];
    let mut track_tilt = |sim: &Sim| {
        for (i, t) in max_tilt_rad.iter_mut().enumerate() {
            *t = t.max(sim.box_tilt_rad(i));
        }
    };
    let zero = JointVec::zeros();
    for _ in 0..200 {
        sim.step(&zero);
    }
    let before = sim.box_poses();
    let dt = 1e-3;
    let ramp_s = 0.05;
    let mut s_des = 0.0;
    let mut t = 0.0;
    let mut st = ArmState::default();
    while s_des < travel_m || t < travel_m / SPEED_M_S + 0.3 {
        sim.joint_state(&mut st);
        let v = if s_des >= travel_m {
            0.0
        } else {
            SPEED_M_S * (t / ramp_s).min(1.0)
        };
        s_des = (s_des + v * dt).min(travel_m);
        let p_des = start + Vector3::new(dir[0], dir[1], 0.0) * s_des;
        let p = kin.pusher_position(&st.q_rad);
        let v_cmd = Vector3::new(dir[0], dir[1], 0.0) * v + (p_des - p) * 20.0;
        let j = kin.position_jacobian(&st.q_rad);
        let pinv = j.transpose() * (j * j.transpose()).try_inverse().unwrap();
        let null = SMatrix::<f64, N_JOINTS, N_JOINTS>::identity() - pinv * j;
        let qd = pinv * v_cmd + null * (q0 - st.q_rad) * 2.0;
        sim.step(&qd);
        track_tilt(&sim);
        t += dt;
    }
    // Pull back up and let everything settle.
    for _ in 0..300 {
        sim.joint_state(&mut st);
        let j = kin.position_jacobian(&st.q_rad);
        let pinv = j.transpose() * (j * j.transpose()).try_inverse().unwrap();
        sim.step(&(pinv * Vector3::new(-dir[0], -dir[1], 0.0) * 0.05));
        track_tilt(&sim);
    }
    Pushed {
        before,
        after: sim.box_poses(),
        max_tilt_rad,
    }
}
