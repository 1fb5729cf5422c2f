//! The pusher force from joint torques (`slp_control::dynamics`) against the simulator's truth:
//! gravity torques of the arm at rest, and a centred push of a box, where the estimate must match
//! rapier's contact force and the quasi-static `mu m g`.
//!
//! Lives in the root crate because slp-control cannot depend on slp-sim (slp-sim depends on it).
//! Run with `-- --nocapture` to see the measured numbers.
#![allow(clippy::unwrap_used)]

use nalgebra::{Vector2, Vector3};
use slp_control::{
    Dynamics, ForceEstimator, ForceEstimatorConfig, IkConfig, IkSolver, IkTarget, Kinematics,
    PushForceAverager, RobotModel,
};
use slp_hal::lwa3::{EmulatedBus, Lwa3, Lwa3Config, emulated_lwa3_on};
use slp_hal::{Arm, ArmCommand, SimClock};
use slp_hal::{ArmState, JointVec, N_JOINTS};
use slp_sim::scenario::Scenario;
use slp_sim::{LabPlant, Sim, SimConfig};

/// One box far out of the arm's way (the at-rest test must touch nothing).
const FAR_BOX: &str = r#"
name = "far-box"
[table]
center = [0.45, 0.0]
size = [0.50, 0.70]
[[box]]
size = [0.10, 0.06, 0.05]
mass = 0.40
friction = 0.35
start = [0.65, 0.30, 0.0]
goal = [0.65, 0.30, 0.0]
"#;

/// A centred push along +x of a box of known mass and friction.
const PUSHED_BOX: &str = r#"
name = "pushed-box"
[table]
center = [0.45, 0.0]
size = [0.50, 0.70]
[[box]]
size = [0.10, 0.06, 0.05]
mass = 0.60
friction = 0.40
start = [0.45, 0.0, 0.0]
goal = [0.50, 0.0, 0.0]
"#;

fn model(scenario: &Scenario) -> RobotModel {
    RobotModel::lwa3()
        .unwrap()
        .with_pusher_radius(scenario.pusher.radius_m)
        .unwrap()
}

fn state(sim: &Sim) -> ArmState {
    let mut s = ArmState::default();
    sim.joint_state(&mut s);
    s
}

fn ik_at(kin: &Kinematics, p: Vector3<f64>) -> JointVec {
    let ik = IkSolver::new(kin.clone(), IkConfig::default());
    ik.solve_global(&IkTarget::at(p), None).unwrap().q
}

#[test]
fn gravity_torques_match_the_simulators_efforts_at_rest() {
    let scenario = Scenario::from_toml_str(FAR_BOX, "far-box").unwrap();
    let model = model(&scenario);
    let kin = Kinematics::new(&model);
    let dynamics = Dynamics::new(&model);
    let mut q_rand = JointVec::from_column_slice(&[0.4, 0.7, -0.3, 1.3, 0.6, -0.8, 0.2]);
    let mut configs = vec![
        ik_at(&kin, Vector3::new(0.40, 0.0, 0.20)),
        ik_at(&kin, Vector3::new(0.30, -0.25, 0.10)),
        ik_at(&kin, Vector3::new(0.55, 0.10, 0.05)),
        q_rand,
    ];
    q_rand[1] = -0.9;
    q_rand[3] = 0.4;
    configs.push(q_rand);
    let mut worst_rel: f64 = 0.0;
    for (k, q0) in configs.iter().enumerate() {
        let mut sim = Sim::new(&model, &scenario, &SimConfig::default(), q0).unwrap();
        // The servo catches the initial sag within ~30 ms; average the last 100 ms.
        let mut sum_sim = JointVec::zeros();
        let mut sum_model = JointVec::zeros();
        let n = 100;
        for step in 0..400 {
            sim.step(&JointVec::zeros());
            if step >= 400 - n {
                let s = state(&sim);
                sum_sim += s.effort_nm;
                sum_model += dynamics.gravity_torques(&s.q_rad);
                assert_eq!(sim.pusher_contact_force_world(), [0.0; 3]);
            }
        }
        let tau_sim = sum_sim / n as f64;
        let tau_model = sum_model / n as f64;
        let err = (tau_sim - tau_model).abs();
        let rel = err.norm() / tau_model.norm().max(1.0);
        worst_rel = worst_rel.max(rel);
        println!(
            "config {k}: |g| = {:.3} N m, max joint error {:.2e} N m, relative {:.2e}",
            tau_model.norm(),
            err.max(),
            rel
        );
        for i in 0..N_JOINTS {
            // f32 physics: a few mN m, or 0.2 % of the joint's torque.
            let tol = 5e-3 + 2e-3 * tau_model[i].abs();
            assert!(
                err[i] < tol,
                "config {k} joint {i}: sim {} vs model {}",
                tau_sim[i],
                tau_model[i]
            );
        }
        // No contact: the motor torque is the whole effort.
        let motor = sim.motor_effort_nm();
        assert!((motor - state(&sim).effort_nm).norm() < 1e-12);
    }
    println!("worst relative gravity-torque error {worst_rel:.2e}");
}

/// Per-step record of the push.
struct Sample {
    state: ArmState,
    motor_nm: JointVec,
    truth_on_pusher_n: Vector3<f64>,
    pusher_x_m: f64,
}

/// What a push is driven through: the simulator's arm directly (a step of 1 ms, the efforts
/// its motor torques), or the LWA3 driver on the simulated lab (a cycle of 4 ms over the
/// emulated bus, the efforts from the modules' motor currents).
trait PushRig {
    /// The joints as the stack would read them.
    fn state(&mut self) -> ArmState;
    /// One control period at joint velocities `qd`.
    fn step(&mut self, qd: &JointVec);
    /// The period, s.
    fn dt_s(&self) -> f64;
    /// The simulator's truth after the period: the contact force on the pusher, and the
    /// motor torques.
    fn truth(&self) -> (Vector3<f64>, JointVec);
}

impl PushRig for Sim {
    fn state(&mut self) -> ArmState {
        state(self)
    }
    fn step(&mut self, qd: &JointVec) {
        Sim::step(self, qd);
    }
    fn dt_s(&self) -> f64 {
        1e-3
    }
    fn truth(&self) -> (Vector3<f64>, JointVec) {
        let f = self.pusher_contact_force_world();
        (Vector3::new(f[0], f[1], f[2]), self.motor_effort_nm())
    }
}

/// The LWA3 driver on the simulated lab.
type LabArm = Lwa3<EmulatedBus<SimClock, LabPlant>>;

impl PushRig for LabArm {
    fn state(&mut self) -> ArmState {
        let mut s = ArmState::default();
        self.read(&mut s).unwrap();
        s
    }
    fn step(&mut self, qd: &JointVec) {
        self.write(&ArmCommand::velocity(*qd)).unwrap();
    }
    fn dt_s(&self) -> f64 {
        1.0 / self.info().control_rate_hz
    }
    fn truth(&self) -> (Vector3<f64>, JointVec) {
        self.bus().emulator().plant().sim().truth()
    }
}

/// The simulator of `scenario` with the arm at `q0`.
fn sim_at(scenario: &Scenario, q0: &JointVec) -> Sim {
    Sim::new(&model(scenario), scenario, &SimConfig::default(), q0).unwrap()
}

/// The LWA3 driver, active, on the simulated lab of `scenario` with the arm at `q0`.
fn lab_at(scenario: &Scenario, q0: &JointVec) -> LabArm {
    let model = model(scenario);
    let cfg = Lwa3Config::new(model.joint_names(), model.limits);
    let plant = LabPlant::new(sim_at(scenario, q0));
    let mut arm = emulated_lwa3_on(cfg, q0, SimClock::new(), plant).unwrap();
    arm.configure().unwrap();
    arm.activate().unwrap();
    arm
}

/// Drives the pusher of the arm `rig` builds straight along +x into the middle of the box's -x
/// edge at `speed_m_s` (resolved-rate control on the position Jacobian, posture held in the
/// null space), and records every period.
fn push<R: PushRig>(
    scenario: &Scenario,
    speed_m_s: f64,
    rig: impl FnOnce(&Scenario, &JointVec) -> R,
) -> (Vec<Sample>, f64) {
    let model = model(scenario);
    let kin = Kinematics::new(&model);
    let b = &scenario.boxes[0];
    let r = scenario.pusher.radius_m;
    let contact_x = b.start.x_m - 0.5 * b.size_m[0] - r;
    let z = r + 0.005;
    let start = Vector3::new(contact_x - 0.02, b.start.y_m, z);
    let q0 = ik_at(&kin, start);
    let mut sim = rig(scenario, &q0);
    let dt = sim.dt_s();
    let settle_s = 0.2;
    let travel_m = 0.02 + 0.05;
    let ramp_s = 0.1;
    let total_s = settle_s + travel_m / speed_m_s + ramp_s + 0.05;
    let mut samples = Vec::new();
    let mut x_des = start.x;
    let mut t = 0.0;
    let mut s = sim.state();
    while t < total_s {
        // Trapezoid-ish speed profile: ramp up over ramp_s, stop after travel_m.
        let v = if t < settle_s || x_des >= start.x + travel_m {
            0.0
        } else {
            speed_m_s * ((t - settle_s) / ramp_s).min(1.0)
        };
        x_des += v * dt;
        let p_des = Vector3::new(x_des, start.y, start.z);
        let p = kin.pusher_position(&s.q_rad);
        let v_cmd = Vector3::new(v, 0.0, 0.0) + (p_des - p) * 20.0;
        let j = kin.position_jacobian(&s.q_rad);
        let jjt_inv = (j * j.transpose()).try_inverse().unwrap();
        let pinv = j.transpose() * jjt_inv;
        let null = nalgebra::SMatrix::<f64, N_JOINTS, N_JOINTS>::identity() - pinv * j;
        let qd = pinv * v_cmd + null * (q0 - s.q_rad) * 2.0;
        sim.step(&qd);
        t += dt;
        let (truth_on_pusher_n, motor_nm) = sim.truth();
        s = sim.state();
        samples.push(Sample {
            state: s,
            motor_nm,
            truth_on_pusher_n,
            pusher_x_m: kin.pusher_position(&s.q_rad).x,
        });
    }
    (samples, contact_x)
}

struct PushReport {
    truth_mean_n: f64,
    est_mean_n: f64,
    est_std_n: f64,
    est_count: usize,
    truth_count: usize,
    raw_mean_n: f64,
    free_noise_n: f64,
    /// Per step in contact: mean and RMS of estimate minus truth along the push, N.
    bias_n: f64,
    rms_n: f64,
    /// RMS of the same over the steady part of the contact, N.
    steady_rms_n: f64,
    /// Mean of the true force along the push over the steady part of the contact, N.
    steady_truth_mean_n: f64,
    /// Mean vertical force the pusher applies (friction at the contact), N.
    truth_up_n: f64,
}

impl PushReport {
    /// The figures both pushes print: truth, estimate and their per-period difference.
    fn describe(&self) -> String {
        format!(
            "truth mean {:.3} N over {} periods; estimate mean {:.3} N over {} periods (std \
             {:.3} N); per period estimate - truth: bias {:+.4} N, rms {:.4} N (steady {:.4} N); \
             free-motion noise {:.4} N",
            self.truth_mean_n,
            self.truth_count,
            self.est_mean_n,
            self.est_count,
            self.est_std_n,
            self.bias_n,
            self.rms_n,
            self.steady_rms_n,
            self.free_noise_n,
        )
    }
}

fn evaluate(samples: &[Sample], contact_x: f64, model: &RobotModel) -> PushReport {
    let mut est = ForceEstimator::new(Dynamics::new(model), ForceEstimatorConfig::default());
    let with_motor = |s: &Sample| ArmState {
        effort_nm: s.motor_nm,
        ..s.state
    };
    // Baseline: the 100 ms of free motion at push speed that end 3 mm before the contact.
    let free: Vec<ArmState> = samples
        .iter()
        .filter(|s| s.pusher_x_m < contact_x - 0.003 && s.pusher_x_m > contact_x - 0.006)
        .map(with_motor)
        .collect();
    assert!(free.len() >= 20, "{} free samples", free.len());
    est.calibrate_baseline(free.iter());
    let free_noise = {
        let f: Vec<f64> = free.iter().map(|s| est.estimate(s).force_n.x).collect();
        let m = f.iter().sum::<f64>() / f.len() as f64;
        (f.iter().map(|x| (x - m).powi(2)).sum::<f64>() / f.len() as f64).sqrt()
    };
    let dir = Vector2::new(1.0, 0.0);
    let mut avg = PushForceAverager::new(dir, 0.2);
    let mut raw_avg = PushForceAverager::new(dir, f64::NEG_INFINITY);
    let raw_est = ForceEstimator::new(Dynamics::new(model), ForceEstimatorConfig::default());
    let (mut truth_sum, mut truth_n) = (0.0, 0usize);
    let (mut err_sum, mut err_sq, mut up_sum) = (0.0, 0.0, 0.0);
    let (mut steady_sq, mut steady_n, mut steady_truth) = (0.0, 0usize, 0.0);
    let x_stop = samples.last().map_or(0.0, |s| s.pusher_x_m);
    // Like the executor: after the approach (from the end of the baseline window on).
    for s in samples.iter().filter(|s| s.pusher_x_m >= contact_x - 0.003) {
        avg.add_state(&est, &with_motor(s));
        // The pusher applies minus the contact force on it.
        let applied = -s.truth_on_pusher_n;
        if applied.x > 0.2 {
            truth_sum += applied.x.hypot(applied.y);
            truth_n += 1;
            let e = est.estimate(&with_motor(s)).force_n.x - applied.x;
            err_sum += e;
            err_sq += e * e;
            // Steady: 20 ms after the impact at contact, and before the pusher stops.
            if truth_n > 20 && s.pusher_x_m < x_stop - 0.001 {
                steady_sq += e * e;
                steady_n += 1;
                steady_truth += applied.x;
            }
            up_sum += applied.z;
            // The raw joint_state effort over the same samples.
            raw_avg.add_state(&raw_est, &s.state);
        }
    }
    PushReport {
        truth_mean_n: truth_sum / truth_n.max(1) as f64,
        est_mean_n: avg.mean_force_n().unwrap_or(0.0),
        est_std_n: avg.std_along_n().unwrap_or(f64::NAN),
        est_count: avg.count(),
        truth_count: truth_n,
        raw_mean_n: raw_avg.mean_along_n().unwrap_or(0.0),
        free_noise_n: free_noise,
        bias_n: err_sum / truth_n.max(1) as f64,
        rms_n: (err_sq / truth_n.max(1) as f64).sqrt(),
        steady_rms_n: (steady_sq / steady_n.max(1) as f64).sqrt(),
        steady_truth_mean_n: steady_truth / steady_n.max(1) as f64,
        truth_up_n: up_sum / truth_n.max(1) as f64,
    }
}

#[test]
fn push_force_from_motor_torques_matches_the_contact_force_and_mu_m_g() {
    let scenario = Scenario::from_toml_str(PUSHED_BOX, "pushed-box").unwrap();
    let model = model(&scenario);
    let b = &scenario.boxes[0];
    let mu_m_g = b.friction * b.mass_kg * 9.81;
    let (samples, contact_x) = push(&scenario, 0.03, sim_at);
    let r = evaluate(&samples, contact_x, &model);
    // The pusher-box friction (0.2) also lifts the box a little: the table carries m g - F_up.
    let mu_n = b.friction * (b.mass_kg * 9.81 - r.truth_up_n);
    println!(
        "push 3 cm/s (1 kHz steps): {}; mu m g = {:.3} N, mu (m g - F_up) = {:.3} N (F_up {:.3} \
         N); the raw joint_state effort gives {:.3} N",
        r.describe(),
        mu_m_g,
        mu_n,
        r.truth_up_n,
        r.raw_mean_n
    );
    assert!(r.truth_count > 500, "contact for {} steps", r.truth_count);
    // Measured: +0.7 % on the mean, bias +0.01 N; rms 0.26 N per step over the whole contact,
    // from the first ~15 ms (the impact's impulse goes into the arm's inertia before the servo
    // takes it up), 0.03 N once steady.
    assert!(
        (r.est_mean_n - r.truth_mean_n).abs() < 0.05 * r.truth_mean_n,
        "estimate {} vs truth {}",
        r.est_mean_n,
        r.truth_mean_n
    );
    assert!(
        r.steady_rms_n < 0.05 * r.truth_mean_n,
        "rms {}",
        r.steady_rms_n
    );
    // The simulator's friction itself, once the push is steady: Coulomb's mu times the load the
    // table carries (measured: 2.14 N, 2 % under it; the mean over the whole contact, impact and
    // stop included, is 3.5 % lower still, and the estimate above follows that mean).
    assert!(
        (r.steady_truth_mean_n - mu_n).abs() < 0.03 * mu_n,
        "steady contact force {} vs mu (m g - F_up) {}",
        r.steady_truth_mean_n,
        mu_n
    );
    assert!(
        (r.est_mean_n - mu_m_g).abs() < 0.15 * mu_m_g,
        "estimate {} vs mu m g {}",
        r.est_mean_n,
        mu_m_g
    );
    // Sim::joint_state reports the motor torques (what an LWA3 module's current measures), so
    // the force estimated from it is the same as from the motor torques above.
    assert!(
        (r.raw_mean_n - r.est_mean_n).abs() < 0.02 * r.truth_mean_n,
        "joint_state's effort gives {} N, the motor torques {} N",
        r.raw_mean_n,
        r.est_mean_n
    );

    // Cost of one estimate (informative only: shared cores, test profile at opt-level 2).
    let est = ForceEstimator::new(Dynamics::new(&model), ForceEstimatorConfig::default());
    let probe: Vec<ArmState> = samples.iter().map(|s| s.state).collect();
    let t0 = std::time::Instant::now();
    let mut acc = 0.0;
    for s in &probe {
        acc += std::hint::black_box(est.estimate(std::hint::black_box(s)))
            .force_n
            .x;
    }
    let ns = t0.elapsed().as_nanos() as f64 / probe.len() as f64;
    let t0 = std::time::Instant::now();
    for s in &probe {
        acc += std::hint::black_box(
            est.dynamics()
                .gravity_torques(std::hint::black_box(&s.q_rad)),
        )[1];
    }
    let ns_g = t0.elapsed().as_nanos() as f64 / probe.len() as f64;
    println!("gravity_torques: {ns_g:.0} ns");
    println!(
        "one estimate: {ns:.0} ns ({} samples, checksum {acc:.3})",
        probe.len()
    );
}

/// The push force through the LWA3 driver on the simulated lab: the emulated modules report the
/// simulated arm's servo torques as motor currents (through the bundled motor constants, friction
/// included), the driver reads one module's current per 4 ms cycle and converts it back, and the
/// estimate from those efforts must match the simulator's contact force.
#[test]
fn push_force_from_the_emulated_motor_currents_matches_the_contact_force() {
    let scenario = Scenario::from_toml_str(PUSHED_BOX, "pushed-box").unwrap();
    let model = model(&scenario);
    let (mut samples, contact_x) = push(&scenario, 0.03, lab_at);
    let truth_motor: Vec<JointVec> = samples.iter().map(|s| s.motor_nm).collect();
    // The estimate the stack makes: from the driver's efforts, the baseline taken before contact.
    for s in &mut samples {
        s.motor_nm = s.state.effort_nm;
    }
    let r = evaluate(&samples, contact_x, &model);
    let torque_err = samples
        .iter()
        .zip(&truth_motor)
        .map(|(s, t)| (s.motor_nm - t).amax())
        .fold(0.0, f64::max);
    println!("largest joint torque error from the currents: {torque_err:.3} N m");
    println!(
        "LWA3 driver on the simulated lab, push 3 cm/s (4 ms cycles), the estimate from the \
         currents: {}",
        r.describe()
    );
    assert!(r.truth_count > 100, "contact for {} cycles", r.truth_count);
    assert!(
        (r.est_mean_n - r.truth_mean_n).abs() < 0.10 * r.truth_mean_n,
        "estimate from the currents {} vs truth {}",
        r.est_mean_n,
        r.truth_mean_n
    );
}
