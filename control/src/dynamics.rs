//! Static arm dynamics and the pusher's contact force from joint efforts.
//!
//! - [`Dynamics::gravity_torques`]: the joint torques that hold the arm still against gravity,
//!   from the URDF's link masses and centres of mass (link 7 carries the pusher link too, as in
//!   the simulator).
//! - [`ForceEstimator`]: the force the pusher exerts on what it touches, from a measured
//!   [`ArmState`], by solving `J_pos^T F = tau - g(q) - tau_baseline` in the least-squares sense
//!   with the 3 x 7 position Jacobian at the sphere centre (paper notes III-B, "Position-controlled
//!   pushing": `J^T F = tau`).
//! - [`PushForceAverager`]: the mean of those estimates over a push's contact, the learner's
//!   `Observation::mean_force_n`.
//!
//! # What the effort must be
//! The estimator expects `effort_nm` to be the **motor** torque (what an LWA3 module's current
//! measures, `K_t I`): `tau_motor = M(q) qdd + C(q, qd) + g(q) - J^T F_on_pusher`. Quasi-static
//! (slow pushes, small accelerations), `tau_motor - g(q) = J^T F` with `F` the force the pusher
//! applies. A torque that already includes the contact's `J^T F_on_pusher` (the total of every
//! constraint on the joints, e.g. an inverse-dynamics reconstruction from the measured motion) has
//! the contact cancelled out and gives `F = 0`.
//!
//! # Frames
//! World = robot base frame, z up (see [`crate::kinematics`]). Forces are in world axes, N.

use nalgebra::{Matrix3, Vector2, Vector3};
use slp_hal::{ArmState, JointVec, N_JOINTS};

use crate::kinematics::{ChainFrames, Kinematics, Matrix3x7};
use crate::model::RobotModel;

/// Gravitational acceleration, m/s^2: the simulator's value (`slp-sim` sets rapier's gravity to
/// `-9.81` z).
pub const GRAVITY_M_S2: f64 = 9.81;

/// The arm's mass distribution: what gravity compensation needs.
///
/// # Real-time
/// Every method after [`Dynamics::new`] is allocation-free.
#[derive(Clone, Debug)]
pub struct Dynamics {
    kin: Kinematics,
    /// Joint axes in their link frames (unit).
    axis_local: [Vector3<f64>; N_JOINTS],
    /// Mass of link `i + 1` (link 7 with the pusher link), kg.
    mass_kg: [f64; N_JOINTS],
    /// Its centre of mass in its link frame, m.
    com_link_m: [Vector3<f64>; N_JOINTS],
    gravity_m_s2: f64,
}

impl Dynamics {
    /// Takes the masses and centres of mass from the model, with gravity [`GRAVITY_M_S2`].
    ///
    /// # Real-time
    /// Not for the control loop (it copies the model's numbers once).
    #[must_use]
    pub fn new(model: &RobotModel) -> Self {
        let axis_local = core::array::from_fn(|i| model.joints[i].axis.into_inner());
        let mut mass_kg: [f64; N_JOINTS] = core::array::from_fn(|i| model.links[i + 1].mass_kg);
        let mut com_link_m: [Vector3<f64>; N_JOINTS] =
            core::array::from_fn(|i| model.links[i + 1].t_link_com.translation.vector);
        // The pusher is rigid on the flange (link 7's frame): lump it into link 7.
        let p = &model.pusher.inertia;
        let c_p = (model.pusher.t_flange_pusher * p.t_link_com)
            .translation
            .vector;
        let last = N_JOINTS - 1;
        let m = mass_kg[last] + p.mass_kg;
        if m > 0.0 {
            com_link_m[last] = (com_link_m[last] * mass_kg[last] + c_p * p.mass_kg) / m;
        }
        mass_kg[last] = m;
        Self {
            kin: Kinematics::new(model),
            axis_local,
            mass_kg,
            com_link_m,
            gravity_m_s2: GRAVITY_M_S2,
        }
    }

    /// The same with another gravitational acceleration, m/s^2 (e.g. 9.80665, or a local value).
    #[must_use]
    pub fn with_gravity(mut self, gravity_m_s2: f64) -> Self {
        self.gravity_m_s2 = gravity_m_s2;
        self
    }

    /// The kinematics this uses.
    #[must_use]
    pub fn kinematics(&self) -> &Kinematics {
        &self.kin
    }

    /// The total mass moved by the joints (links 1..7 and the pusher), kg.
    #[must_use]
    pub fn moving_mass_kg(&self) -> f64 {
        self.mass_kg.iter().sum()
    }

    /// The joint torques that hold the arm still at `q` against gravity, N m: the sum over links
    /// of `J_com,i^T m_i g_up`. A motor torque equal to this keeps the arm at rest.
    ///
    /// # Real-time
    /// Allocation-free: one forward pass and a tip-to-base sweep (about 0.25 us, measured in the
    /// root crate's `tests/force.rs`).
    #[must_use]
    pub fn gravity_torques(&self, q: &JointVec) -> JointVec {
        let mut frames = ChainFrames::default();
        self.kin.forward(q, &mut frames);
        self.gravity_torques_of(&frames)
    }

    /// [`Self::gravity_torques`] for link frames already computed by [`Kinematics::forward`].
    ///
    /// # Real-time
    /// Allocation-free.
    #[must_use]
    pub fn gravity_torques_of(&self, frames: &ChainFrames) -> JointVec {
        let up = Vector3::new(0.0, 0.0, self.gravity_m_s2);
        let mut tau = JointVec::zeros();
        // Mass and first moment (sum m_i c_i) of the links beyond each joint.
        let mut mass = 0.0;
        let mut moment = Vector3::zeros();
        for i in (0..N_JOINTS).rev() {
            let t = &frames.t_world_link[i];
            let com = t * nalgebra::Point3::from(self.com_link_m[i]);
            mass += self.mass_kg[i];
            moment += com.coords * self.mass_kg[i];
            let axis = t.rotation * self.axis_local[i];
            let origin = t.translation.vector;
            // Torque about joint i of the weight of everything beyond it, reversed to hold it.
            tau[i] = axis.cross(&(moment - origin * mass)).dot(&up);
        }
        tau
    }
}

/// Settings of the [`ForceEstimator`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForceEstimatorConfig {
    /// Damping of the least-squares solve, m (the `lambda` of `(J J^T + lambda^2 I) F = J tau`):
    /// limits the force that an unexplained torque can produce near a singularity. Default 1e-3:
    /// `lambda^2 = 1e-6 m^2`, negligible unless `J J^T` is close to singular.
    pub damping_m: f64,
}

impl Default for ForceEstimatorConfig {
    fn default() -> Self {
        Self { damping_m: 1e-3 }
    }
}

/// One force estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForceEstimate {
    /// The force the pusher exerts on what it touches, world axes, N (the contact force on the
    /// pusher is its negative). Zero-ish in free motion.
    pub force_n: Vector3<f64>,
    /// The external joint torque that was explained: `tau - g(q) - baseline`, N m.
    pub external_torque_nm: JointVec,
    /// The part of it that no force at the pusher centre explains, `|tau_ext - J^T F|`, N m:
    /// large when something else loads the arm (a link or the stem touching, a moment at the
    /// sphere, acceleration, a wrong payload), or when the effort is not a motor torque.
    pub residual_nm: f64,
}

impl ForceEstimate {
    /// The force's component along a horizontal world direction (normalised here), N.
    #[must_use]
    pub fn along(&self, dir_xy: Vector2<f64>) -> f64 {
        let n = dir_xy.norm();
        if n > 0.0 {
            (self.force_n.x * dir_xy.x + self.force_n.y * dir_xy.y) / n
        } else {
            0.0
        }
    }

    /// The magnitude of the force's horizontal part, `hypot(Fx, Fy)`, N.
    #[must_use]
    pub fn planar_magnitude_n(&self) -> f64 {
        self.force_n.x.hypot(self.force_n.y)
    }
}

/// The pusher's contact force from joint efforts (motor torques): solves
/// `J_pos(q)^T F = tau - g(q) - tau_baseline` for the force `F` at the sphere centre.
///
/// Neglected: the arm's inertial and Coriolis torques (a push moves the pusher at a few cm/s
/// with small accelerations; a free-motion [baseline](Self::calibrate_baseline) removes what is
/// steady), joint friction (none in the simulator; on the LWA3 it is unmodelled and needs the
/// baseline), and any moment at the contact (friction at the sphere's surface; it shows in the
/// residual).
///
/// # Real-time
/// [`Self::estimate`] is allocation-free: one forward pass, a 3 x 3 Cholesky solve (about 0.4 us,
/// measured in the root crate's `tests/force.rs`).
#[derive(Clone, Debug)]
pub struct ForceEstimator {
    dynamics: Dynamics,
    cfg: ForceEstimatorConfig,
    baseline_nm: JointVec,
}

impl ForceEstimator {
    /// An estimator with no baseline.
    #[must_use]
    pub fn new(dynamics: Dynamics, cfg: ForceEstimatorConfig) -> Self {
        Self {
            dynamics,
            cfg,
            baseline_nm: JointVec::zeros(),
        }
    }

    /// The dynamics model it uses.
    #[must_use]
    pub fn dynamics(&self) -> &Dynamics {
        &self.dynamics
    }

    /// The joint-torque baseline subtracted from every estimate, N m.
    #[must_use]
    pub fn baseline_nm(&self) -> &JointVec {
        &self.baseline_nm
    }

    /// Sets the baseline to the mean of `tau - g(q)` over `states`: samples taken while the arm
    /// moves freely just before contact, so the estimate reads zero there. It absorbs what is
    /// steady over a push and unmodelled (joint friction at the push's speed, a payload or mass
    /// error, the servo's steady effort). Non-finite samples are skipped; with no usable sample
    /// the baseline is reset to zero. Returns how many samples were used.
    ///
    /// # Real-time
    /// Allocation-free (it iterates).
    pub fn calibrate_baseline<'a>(
        &mut self,
        states: impl IntoIterator<Item = &'a ArmState>,
    ) -> usize {
        let mut sum = JointVec::zeros();
        let mut n = 0usize;
        for s in states {
            let ext = s.effort_nm - self.dynamics.gravity_torques(&s.q_rad);
            if ext.iter().all(|v| v.is_finite()) {
                sum += ext;
                n += 1;
            }
        }
        self.baseline_nm = if n > 0 {
            sum / n as f64
        } else {
            JointVec::zeros()
        };
        n
    }

    /// Forgets the baseline.
    pub fn clear_baseline(&mut self) {
        self.baseline_nm = JointVec::zeros();
    }

    /// The force estimate for one measured state. A non-finite input gives non-finite output
    /// (NaN propagates; the caller's averager skips it).
    ///
    /// # Real-time
    /// Allocation-free.
    #[must_use]
    pub fn estimate(&self, state: &ArmState) -> ForceEstimate {
        let mut frames = ChainFrames::default();
        self.dynamics.kin.forward(&state.q_rad, &mut frames);
        // One forward pass serves both the Jacobian and gravity.
        let p = frames.t_world_pusher.translation.vector;
        let mut j = Matrix3x7::zeros();
        for i in 0..N_JOINTS {
            let t = &frames.t_world_link[i];
            let axis = t.rotation * self.dynamics.axis_local[i];
            j.set_column(i, &axis.cross(&(p - t.translation.vector)));
        }
        let g = self.dynamics.gravity_torques_of(&frames);
        let ext = state.effort_nm - g - self.baseline_nm;
        let force = solve_force(&j, &ext, self.cfg.damping_m);
        let residual = (ext - j.transpose() * force).norm();
        ForceEstimate {
            force_n: force,
            external_torque_nm: ext,
            residual_nm: residual,
        }
    }
}

/// Damped least squares: `F = (J J^T + lambda^2 I)^-1 J tau`.
fn solve_force(j: &Matrix3x7<f64>, tau: &JointVec, damping_m: f64) -> Vector3<f64> {
    let a = j * j.transpose() + Matrix3::identity() * (damping_m * damping_m);
    let b = j * tau;
    match a.cholesky() {
        Some(c) => c.solve(&b),
        None => Vector3::repeat(f64::NAN),
    }
}

/// The mean pusher force over a push's contact, from a stream of [`ForceEstimate`]s.
///
/// A sample counts as contact when its force along the push direction exceeds
/// `contact_threshold_n`; only those enter the means, so they are means over the contact time
/// at a fixed sample rate, like `PushOutcome::mean_force_n` of the planner (the mean of the
/// horizontal force magnitude while in contact). The threshold should sit above the free-motion
/// noise of the estimate; it biases the mean of a force near it upwards.
///
/// # Real-time
/// [`Self::add`] is allocation-free and O(1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PushForceAverager {
    dir_xy: Vector2<f64>,
    contact_threshold_n: f64,
    count: usize,
    sum_along_n: f64,
    sum_sq_along_n2: f64,
    sum_planar_n: f64,
    sum_residual_nm: f64,
}

impl PushForceAverager {
    /// An averager for a push along the horizontal world direction `dir_xy` (normalised here; a
    /// zero or non-finite direction counts nothing).
    #[must_use]
    pub fn new(dir_xy: Vector2<f64>, contact_threshold_n: f64) -> Self {
        let n = dir_xy.norm();
        let dir_xy = if n.is_finite() && n > 0.0 {
            dir_xy / n
        } else {
            Vector2::repeat(f64::NAN)
        };
        Self {
            dir_xy,
            contact_threshold_n,
            count: 0,
            sum_along_n: 0.0,
            sum_sq_along_n2: 0.0,
            sum_planar_n: 0.0,
            sum_residual_nm: 0.0,
        }
    }

    /// Feeds one estimate; returns whether it counted as contact. Non-finite estimates are
    /// skipped.
    pub fn add(&mut self, est: &ForceEstimate) -> bool {
        let along = est.force_n.x * self.dir_xy.x + est.force_n.y * self.dir_xy.y;
        let planar = est.planar_magnitude_n();
        if !(along.is_finite() && planar.is_finite() && along > self.contact_threshold_n) {
            return false;
        }
        self.count += 1;
        self.sum_along_n += along;
        self.sum_sq_along_n2 += along * along;
        self.sum_planar_n += planar;
        if est.residual_nm.is_finite() {
            self.sum_residual_nm += est.residual_nm;
        }
        true
    }

    /// Estimates the state's force with `estimator` and feeds it ([`Self::add`]).
    pub fn add_state(&mut self, estimator: &ForceEstimator, state: &ArmState) -> bool {
        self.add(&estimator.estimate(state))
    }

    /// How many samples counted as contact.
    #[must_use]
    pub fn count(&self) -> usize {
        self.count
    }

    /// The mean horizontal force magnitude over the contact, N: the learner's
    /// `Observation::mean_force_n`. `None` before any contact sample.
    #[must_use]
    pub fn mean_force_n(&self) -> Option<f64> {
        (self.count > 0).then(|| self.sum_planar_n / self.count as f64)
    }

    /// The mean force component along the push direction over the contact, N.
    #[must_use]
    pub fn mean_along_n(&self) -> Option<f64> {
        (self.count > 0).then(|| self.sum_along_n / self.count as f64)
    }

    /// The standard deviation of the along-direction samples over the contact, N (`None` with
    /// fewer than two samples).
    #[must_use]
    pub fn std_along_n(&self) -> Option<f64> {
        (self.count > 1).then(|| {
            let n = self.count as f64;
            let mean = self.sum_along_n / n;
            ((self.sum_sq_along_n2 - n * mean * mean).max(0.0) / (n - 1.0)).sqrt()
        })
    }

    /// The mean residual of the contact samples, N m (see [`ForceEstimate::residual_nm`]).
    #[must_use]
    pub fn mean_residual_nm(&self) -> Option<f64> {
        (self.count > 0).then(|| self.sum_residual_nm / self.count as f64)
    }

    /// Forgets every sample (keeps the direction and threshold).
    pub fn reset(&mut self) {
        *self = Self {
            count: 0,
            sum_along_n: 0.0,
            sum_sq_along_n2: 0.0,
            sum_planar_n: 0.0,
            sum_residual_nm: 0.0,
            ..*self
        };
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn dynamics() -> Dynamics {
        Dynamics::new(&RobotModel::lwa3().unwrap())
    }

    /// Gravity torque by finite differences of the potential energy, an independent check of
    /// the sweep.
    fn potential_j(d: &Dynamics, q: &JointVec) -> f64 {
        let mut f = ChainFrames::default();
        d.kin.forward(q, &mut f);
        (0..N_JOINTS)
            .map(|i| {
                let c = f.t_world_link[i] * nalgebra::Point3::from(d.com_link_m[i]);
                d.mass_kg[i] * d.gravity_m_s2 * c.z
            })
            .sum()
    }

    #[test]
    fn gravity_torques_are_the_gradient_of_the_potential() {
        let d = dynamics();
        for q in [
            JointVec::zeros(),
            JointVec::from_column_slice(&[0.3, 0.8, -0.4, 1.2, 0.5, -0.9, 0.2]),
            JointVec::from_column_slice(&[-1.0, -0.5, 1.5, -1.0, -2.0, 1.5, 3.0]),
        ] {
            let tau = d.gravity_torques(&q);
            for i in 0..N_JOINTS {
                let h = 1e-6;
                let mut qp = q;
                let mut qm = q;
                qp[i] += h;
                qm[i] -= h;
                let grad = (potential_j(&d, &qp) - potential_j(&d, &qm)) / (2.0 * h);
                assert!(
                    (tau[i] - grad).abs() < 1e-6,
                    "joint {i}: {} vs {grad}",
                    tau[i]
                );
            }
        }
        // Straight up, nothing to hold; joint 1 (vertical axis) never holds anything.
        assert!(d.gravity_torques(&JointVec::zeros()).norm() < 1e-9);
    }

    #[test]
    fn a_known_force_is_recovered_with_zero_residual() {
        let d = dynamics();
        let q = JointVec::from_column_slice(&[0.2, 0.9, 0.0, 1.1, 0.0, 1.0, 0.0]);
        let j = d.kinematics().position_jacobian(&q);
        let f = Vector3::new(3.0, -1.0, 0.5);
        let state = ArmState {
            q_rad: q,
            effort_nm: d.gravity_torques(&q) + j.transpose() * f,
            ..ArmState::default()
        };
        let est = ForceEstimator::new(d, ForceEstimatorConfig::default()).estimate(&state);
        assert!((est.force_n - f).norm() < 1e-4, "{:?}", est.force_n);
        assert!(est.residual_nm < 1e-4, "{}", est.residual_nm);
        assert!((est.along(Vector2::new(2.0, 0.0)) - 3.0).abs() < 1e-4);
    }

    #[test]
    fn a_torque_no_pusher_force_explains_shows_in_the_residual() {
        let d = dynamics();
        let q = JointVec::from_column_slice(&[0.2, 0.9, 0.0, 1.1, 0.0, 1.0, 0.0]);
        let mut tau = d.gravity_torques(&q);
        // A pure moment about the tool axis: joint 7 alone, no force at the centre explains it
        // (joint 7's axis passes through the sphere centre).
        tau[6] += 0.5;
        let state = ArmState {
            q_rad: q,
            effort_nm: tau,
            ..ArmState::default()
        };
        let est = ForceEstimator::new(d, ForceEstimatorConfig::default()).estimate(&state);
        assert!(est.force_n.norm() < 1e-3, "{:?}", est.force_n);
        assert!((est.residual_nm - 0.5).abs() < 1e-3, "{}", est.residual_nm);
    }

    #[test]
    fn baseline_zeroes_free_motion_and_averager_counts_contact_only() {
        let d = dynamics();
        let q = JointVec::from_column_slice(&[0.2, 0.9, 0.0, 1.1, 0.0, 1.0, 0.0]);
        let j = d.kinematics().position_jacobian(&q);
        let bias = JointVec::from_column_slice(&[0.1, -0.2, 0.05, 0.3, 0.0, -0.02, 0.01]);
        let free = ArmState {
            q_rad: q,
            effort_nm: d.gravity_torques(&q) + bias,
            ..ArmState::default()
        };
        let mut e = ForceEstimator::new(d.clone(), ForceEstimatorConfig::default());
        assert_eq!(e.calibrate_baseline([free, free].iter()), 2);
        assert!(e.estimate(&free).force_n.norm() < 1e-9);
        let f = Vector3::new(2.0, 1.0, 0.0);
        let push = ArmState {
            effort_nm: free.effort_nm + j.transpose() * f,
            ..free
        };
        let mut avg = PushForceAverager::new(Vector2::new(1.0, 0.0), 0.5);
        assert!(!avg.add_state(&e, &free));
        assert_eq!(avg.mean_force_n(), None);
        for _ in 0..3 {
            assert!(avg.add_state(&e, &push));
        }
        let nan = ArmState {
            effort_nm: JointVec::repeat(f64::NAN),
            ..free
        };
        assert!(!avg.add_state(&e, &nan));
        assert_eq!(avg.count(), 3);
        assert!((avg.mean_along_n().unwrap() - 2.0).abs() < 1e-3);
        assert!((avg.mean_force_n().unwrap() - 5f64.sqrt()).abs() < 1e-3);
        assert!(avg.std_along_n().unwrap() < 1e-6);
        avg.reset();
        assert_eq!(avg.count(), 0);
        e.clear_baseline();
        assert_eq!(e.baseline_nm(), &JointVec::zeros());
    }
}
