//! One physics step: the joints' servo set-points, scheduled knocks, the planar friction of the
//! table and the pusher in two halves around rapier's step, and the joint efforts after it.

use nalgebra::{SMatrix, Vector3};
use rapier3d::math::Vector;
use rapier3d::prelude::JointAxis;
use slp_hal::{Clock, JointVec, N_JOINTS};

use super::contacts::{normal_impulse_n_s, pusher_constraint};
use super::convert::v3;
use super::{Sim, TableFriction};

/// Slip speed below which a box counts as at rest for the planar table friction, m/s (0.1 um
/// per second: 0.04 mm over a 400 s mission at most).
const REST_SLIP_M_S: f64 = 1e-7;

/// Squared slip speed below which a support is at rest without a closer look: half
/// [`REST_SLIP_M_S`], so rounding in the sum of squares cannot carry it past the bound.
const QUICK_REST_SLIP2_M2_S2: f64 = 0.25 * REST_SLIP_M_S * REST_SLIP_M_S;

/// Whether a support's slip `(sx, sy)` counts as at rest: its speed (`hypot`) under
/// [`REST_SLIP_M_S`], or not a number (a NaN speed never makes a box count as moving). The sum
/// of squares settles the common case of a box at rest; near the bound `hypot` decides.
fn slip_below_rest(sx: f64, sy: f64) -> bool {
    if sx * sx + sy * sy < QUICK_REST_SLIP2_M2_S2 {
        return true;
    }
    let speed = sx.hypot(sy);
    speed < REST_SLIP_M_S || speed.is_nan()
}

impl Sim {
    /// Commands the joints' velocities and advances physics by one period.
    ///
    /// Each command is clamped to the joint's velocity limit; a non-finite entry is treated as
    /// zero (the hal wrapper rejects such commands before they get here).
    ///
    /// # Real-time
    /// No allocation in slp's code; rapier allocates inside its pipeline (see [`Sim`]).
    pub fn step(&mut self, qd_cmd_rad_s: &JointVec) {
        let dt = self.dt_s;
        let vmax = self.info.limits.vel_max_rad_s;
        let lo = self.info.limits.pos_min_rad;
        let hi = self.info.limits.pos_max_rad;
        let w = self.max_following_error_rad;
        let (stiffness, damping) = (self.stiffness, self.damping);
        let Some(mb) = self
            .world
            .multibody_joints
            .get_multibody_mut(self.multibody)
        else {
            return;
        };
        for i in 0..N_JOINTS {
            let c = qd_cmd_rad_s[i];
            let v = if c.is_finite() {
                c.clamp(-vmax[i], vmax[i])
            } else {
                0.0
            };
            let Some(link) = mb.link_mut(self.link_ids[i]) else {
                continue;
            };
            let q = f64::from(link.joint.coords()[3]);
            self.q_before[i] = q;
            self.q_ref[i] = (self.q_ref[i] + v * dt)
                .clamp(q - w, q + w)
                .clamp(lo[i], hi[i]);
            link.joint.data.set_motor(
                JointAxis::AngX,
                self.q_ref[i] as f32,
                v as f32,
                stiffness,
                damping,
            );
        }
        let qd = mb.generalized_velocity();
        for d in 0..N_JOINTS {
            self.qd_before[d] = qd[d];
        }
        while let Some(k) = self.knocks.get(self.next_knock).copied() {
            if k.at_ns > self.clock.now_ns() {
                break;
            }
            self.next_knock += 1;
            self.set_box_velocity(k.box_index, k.v_m_s, k.omega_rad_s);
        }

        // The table's and the pusher's friction in two halves around rapier's step (see
        // `TableFriction::Planar`). The pusher's friction over a step: the half after the last
        // step's and the one before this (its reaction is in the joint efforts, not applied to
        // the arm: see `update_effort`).
        let planar = self.table_friction == TableFriction::Planar;
        if planar {
            let carried = (self.carry_impulse_n_s, self.carry_point);
            let before = self.apply_table_friction(0.5);
            self.pusher_friction_n = (carried.0 + before.0) / dt;
            self.pusher_friction_point = if before.0 == Vector3::zeros() {
                carried.1
            } else {
                before.1
            };
        }
        self.world.step();
        if planar {
            (self.carry_impulse_n_s, self.carry_point) = self.apply_table_friction(0.5);
        }
        self.clock.advance_ns(self.period_ns);
        if let Some(mb) = self.world.multibody_joints.get_multibody(self.multibody) {
            for i in 0..N_JOINTS {
                if let Some(link) = mb.link(self.link_ids[i]) {
                    let q = f64::from(link.joint().coords()[3]);
                    self.qd_meas[i] = (q - self.q_before[i]) / dt;
                }
            }
        }
        self.update_effort();
    }

    /// `share` of one step's table friction on every box ([`TableFriction::Planar`]): the
    /// supports' normal impulses of the last step (what the narrow phase holds), the planar
    /// solve of [`crate::friction`] with `share` of their friction limits, and its impulses,
    /// which act at the supports' contact points, applied as their sum and moment; with the
    /// pusher's friction where it presses on a box, applied at its contact point. Returns the
    /// pusher's friction impulse on the boxes (world, N s) and the contact point (the last
    /// box's, where the pusher touches several).
    fn apply_table_friction(&mut self, share: f64) -> (Vector3<f64>, Vector) {
        let pusher_link = self.link_bodies[N_JOINTS - 1];
        let mut pusher_total = Vector3::<f64>::zeros();
        let mut pusher_point = Vector::ZERO;
        for b in &mut self.boxes {
            let Some(body) = self.world.bodies.get(b.body) else {
                continue;
            };
            let com = body.center_of_mass();
            let (v0, w0) = (body.linvel(), body.angvel());
            for (k, &c) in b.supports.iter().enumerate() {
                let mut point = Vector::ZERO;
                if let Some(col) = self.world.colliders.get(c) {
                    let centre = col.position().translation;
                    let r_s = col.shape().as_ball().map_or(0.0, |s| s.radius);
                    point = Vector::new(centre.x, centre.y, centre.z - r_s);
                }
                b.scratch_offsets_m[k] = [f64::from(point.x - com.x), f64::from(point.y - com.y)];
                b.scratch_points[k] = point;
            }
            let z_free = [f64::from(v0.x), f64::from(v0.y), f64::from(w0.z)];
            // A box at rest (every support slipping under REST_SLIP_M_S) is left alone: its
            // velocity is solver noise, kept below that bound by the solve whenever it grows
            // past it. Touching the body costs rapier a modified body in its next step. The
            // test needs only the supports' positions, so a box at rest skips the walk of the
            // contact graph for their loads below.
            if b.scratch_offsets_m.iter().all(|r| {
                slip_below_rest(z_free[0] - z_free[2] * r[1], z_free[1] + z_free[2] * r[0])
            }) {
                continue;
            }
            for (limit, &c) in b.scratch_limits_n_s.iter_mut().zip(&b.supports) {
                *limit = share * b.mu * normal_impulse_n_s(&self.world, c).max(0.0);
            }
            let planar = crate::friction::PlanarBox {
                mass_kg: b.mass_kg,
                inertia_z_kg_m2: b.inertia_z_kg_m2,
                offsets_m: &b.scratch_offsets_m,
                limits_n_s: &b.scratch_limits_n_s,
            };
            let pusher =
                pusher_constraint(&self.world, pusher_link, b.body, share * self.pusher_mu);
            let solved = crate::friction::solve(
                &planar,
                z_free,
                pusher.as_ref().map(|(p, _)| p),
                &mut b.scratch_impulses_n_s,
            );
            let Some(body) = self.world.bodies.get_mut(b.body) else {
                continue;
            };
            if let Some((p, point)) = &pusher
                && solved.pusher_tangent_n_s != 0.0
            {
                let imp = Vector3::new(p.a_t[0], p.a_t[1], 0.0) * solved.pusher_tangent_n_s;
                body.apply_impulse_at_point(v3(&imp), *point, false);
                pusher_total += imp;
                pusher_point = *point;
            }
            // The impulses' sum and moment about the centre of mass (with their tipping part:
            // they act at table level), applied at once.
            let mut total = Vector3::<f64>::zeros();
            let mut moment = Vector3::<f64>::zeros();
            let c = Vector3::new(f64::from(com.x), f64::from(com.y), f64::from(com.z));
            for (imp, point) in b.scratch_impulses_n_s.iter().zip(&b.scratch_points) {
                let f = Vector3::new(imp[0], imp[1], 0.0);
                let r =
                    Vector3::new(f64::from(point.x), f64::from(point.y), f64::from(point.z)) - c;
                total += f;
                moment += r.cross(&f);
            }
            body.apply_impulse(v3(&total), false);
            body.apply_torque_impulse(v3(&moment), false);
        }
        (pusher_total, pusher_point)
    }

    /// Joint torques of the last step from the multibody's equations of motion:
    /// `tau = M(q) (qd_after - qd_before - a_free dt) / dt`, where `a_free` is rapier's
    /// unconstrained generalized acceleration (gravity, Coriolis) and `M` its joint-space mass
    /// matrix. This is the total torque the joint constraints applied: the servo motor's, plus a
    /// joint-limit stop's when one is active, plus the pusher's contact forces mapped to the
    /// joints (J^T f) while it touches something. rapier does not report the multibody motor
    /// impulses themselves (its solver skips their write-back), so with the pusher in contact
    /// this differs from the motor torque by J^T f. `M` and `a_free` are those of the step's
    /// last substep (an O(dt) approximation with several substeps).
    fn update_effort(&mut self) {
        let dt = self.dt_s;
        let Some(mb) = self.world.multibody_joints.get_multibody(self.multibody) else {
            return;
        };
        if mb.ndofs() != N_JOINTS
            || !mb
                .inv_augmented_mass()
                .try_inverse_to(&mut self.scratch_minv)
        {
            self.effort_nm = [f64::NAN; N_JOINTS];
            return;
        }
        let mut minv = SMatrix::<f64, N_JOINTS, N_JOINTS>::zeros();
        for r in 0..N_JOINTS {
            for c in 0..N_JOINTS {
                minv[(r, c)] = f64::from(self.scratch_minv[(r, c)]);
            }
        }
        if !minv.try_inverse_mut() {
            self.effort_nm = [f64::NAN; N_JOINTS];
            return;
        }
        let qd = mb.generalized_velocity();
        let acc = mb.generalized_acceleration();
        // Indexed by dof.
        let mut dv = SMatrix::<f64, N_JOINTS, 1>::zeros();
        for d in 0..N_JOINTS {
            dv[d] = (f64::from(qd[d]) - f64::from(self.qd_before[d]) - f64::from(acc[d]) * dt) / dt;
        }
        let tau = minv * dv;
        // What the servos apply (a module's motor current measures this): the reconstructed
        // total minus the pusher contacts' generalized force, which the multibody's velocity
        // change contains but no motor produced.
        let (_, tau_contact) = self.pusher_contacts(false);
        let tau_friction = self.pusher_friction_torques();
        for i in 0..N_JOINTS {
            self.effort_nm[i] = tau[self.dofs[i]] - tau_contact[i] - tau_friction[i];
        }
    }
}
