//! Reading rapier's contacts: the normal impulses on a collider, the pusher's contact with a box
//! as a constraint of the box's friction solve, and the pusher link's contact forces and their
//! generalized forces on the joints.

use nalgebra::Vector3;
use rapier3d::math::Vector;
use rapier3d::prelude::{ColliderHandle, PhysicsWorld, RigidBodyHandle};
use slp_hal::N_JOINTS;

use super::Sim;

/// The normal impulse rapier's solver wrote back to the active contacts of `collider` in the
/// last step, N s (its substeps summed).
pub(super) fn normal_impulse_n_s(world: &PhysicsWorld, collider: ColliderHandle) -> f64 {
    let mut p = 0.0;
    for pair in world.narrow_phase.contact_pairs_with(collider) {
        for m in pair.solver_manifolds() {
            for sc in m.data.solver_contacts.iter() {
                if let Some(pt) = m.points.get(sc.contact_indices()[0] as usize) {
                    p += f64::from(pt.data.impulse);
                }
            }
        }
    }
    p
}

/// The pusher's contact with box `body` as a constraint of its friction solve: `None` unless
/// exactly one of the pusher link's contact points touches the box and pushed it in the last
/// solve (a positive normal impulse). The direction is the contact normal's horizontal part,
/// the pusher's velocity taken at the contact point.
pub(super) fn pusher_constraint(
    world: &PhysicsWorld,
    pusher_body: RigidBodyHandle,
    body: RigidBodyHandle,
    friction_share: f64,
) -> Option<(crate::friction::PusherConstraint, Vector)> {
    let link = world.bodies.get(pusher_body)?;
    let target = world.bodies.get(body)?;
    let mut found = None;
    let mut count = 0;
    for &pc in link.colliders() {
        for pair in world.narrow_phase.contact_pairs_with(pc) {
            let pusher_is_1 = pair.collider1 == pc;
            let other = if pusher_is_1 {
                pair.collider2
            } else {
                pair.collider1
            };
            if world.colliders.get(other).and_then(|c| c.parent()) != Some(body) {
                continue;
            }
            let Some(own) = world.colliders.get(pc) else {
                continue;
            };
            for m in pair.solver_manifolds() {
                for sc in m.data.solver_contacts.iter() {
                    let Some(pt) = m.points.get(sc.contact_indices()[0] as usize) else {
                        continue;
                    };
                    if pt.data.impulse <= 0.0 {
                        continue;
                    }
                    count += 1;
                    // The solver pushes body 2 along the normal, body 1 against it.
                    let normal = if pusher_is_1 {
                        m.data.normal
                    } else {
                        -m.data.normal
                    };
                    let local = if pusher_is_1 {
                        pt.local_p1
                    } else {
                        pt.local_p2
                    };
                    let point = own.position() * local;
                    found = Some((normal, point, pt.data.impulse));
                }
            }
        }
    }
    if count != 1 {
        return None;
    }
    let (normal, point, impulse) = found?;
    let (nx, ny) = (f64::from(normal.x), f64::from(normal.y));
    let len = nx.hypot(ny);
    if len < 1e-6 {
        return None;
    }
    let (nx, ny) = (nx / len, ny / len);
    let (tx, ty) = (-ny, nx);
    let com = target.center_of_mass();
    let (rx, ry) = (f64::from(point.x - com.x), f64::from(point.y - com.y));
    let v = link.velocity_at_point(point);
    let (vx, vy) = (f64::from(v.x), f64::from(v.y));
    Some((
        crate::friction::PusherConstraint {
            a: [nx, ny, rx * ny - ry * nx],
            b: nx * vx + ny * vy,
            a_t: [tx, ty, rx * ty - ry * tx],
            b_t: tx * vx + ty * vy,
            limit_n_s: friction_share * f64::from(impulse).max(0.0),
        },
        point,
    ))
}

impl Sim {
    /// `J^T f` of the pusher's friction on the pusher (the opposite of its friction on the
    /// boxes over the last step, [`TableFriction::Planar`]), by joint. The planar solve applies
    /// that friction to the boxes only: the arm is a stiff position servo (it tracks its path
    /// within 0.03 mm against the push's own 0.75 N), so its reaction would hardly move the
    /// pusher, but a servo holding its path against it carries it in its torque, so the efforts
    /// (and a force estimate from them) include it. (Applied to the pusher link as a force,
    /// rapier's multibody let the arm fall up to 18 mm behind its path under 0.2 N:
    /// `docs/planner-notes.md`.)
    pub(super) fn pusher_friction_torques(&self) -> [f64; N_JOINTS] {
        let mut tau = [0.0; N_JOINTS];
        if self.pusher_friction_n == Vector3::zeros() {
            return tau;
        }
        let (Some(mb), Some(body)) = (
            self.world.multibody_joints.get_multibody(self.multibody),
            self.world.bodies.get(self.link_bodies[N_JOINTS - 1]),
        ) else {
            return tau;
        };
        let j = mb.body_jacobian(self.link_ids[N_JOINTS - 1]);
        let f = -self.pusher_friction_n;
        let arm = self.pusher_friction_point - body.center_of_mass();
        let arm = Vector3::new(f64::from(arm.x), f64::from(arm.y), f64::from(arm.z));
        let torque = arm.cross(&f);
        let w = [f.x, f.y, f.z, torque.x, torque.y, torque.z];
        for (t, &dof) in tau.iter_mut().zip(&self.dofs) {
            if dof < j.ncols() {
                for (r, wr) in w.iter().enumerate() {
                    *t += f64::from(j[(r, dof)]) * wr;
                }
            }
        }
        tau
    }

    /// The contacts on the pusher link's colliders over the last step: their total force (world,
    /// N; from boxes only when `boxes_only`) and their generalized force, by joint (N m).
    pub(super) fn pusher_contacts(&self, boxes_only: bool) -> (Vector3<f64>, [f64; N_JOINTS]) {
        use rapier3d::utils::OrthonormalBasis;
        let mut force = Vector3::zeros();
        let mut tau = [0.0; N_JOINTS];
        let dt = self.dt_s as f32;
        let last = self.link_bodies[N_JOINTS - 1];
        let Some(body) = self.world.bodies.get(last) else {
            return (force, tau);
        };
        let mb = self.world.multibody_joints.get_multibody(self.multibody);
        let jac = mb.map(|mb| mb.body_jacobian(self.link_ids[N_JOINTS - 1]));
        for &pusher in body.colliders() {
            for pair in self.world.narrow_phase.contact_pairs_with(pusher) {
                let pusher_is_1 = pair.collider1 == pusher;
                let other = if pusher_is_1 {
                    pair.collider2
                } else {
                    pair.collider1
                };
                let other_body = self.world.colliders.get(other).and_then(|c| c.parent());
                if boxes_only && !self.boxes.iter().any(|b| Some(b.body) == other_body) {
                    continue;
                }
                for m in pair.solver_manifolds() {
                    // The solver applies +impulse along force_dir1 = -normal to body 1.
                    let dir1 = -m.data.normal;
                    let t1 = dir1.orthonormal_vector();
                    let t2 = dir1.cross(t1);
                    for sc in m.data.solver_contacts.iter() {
                        let Some(pt) = m.points.get(sc.contact_indices()[0] as usize) else {
                            continue;
                        };
                        let d = &pt.data;
                        let mut f1 = (dir1 * d.impulse
                            + t1 * d.tangent_impulse.x
                            + t2 * d.tangent_impulse.y)
                            / dt;
                        let arm = if pusher_is_1 {
                            d.solver_dp1
                        } else {
                            f1 = -f1;
                            d.solver_dp2
                        };
                        force += Vector3::new(f64::from(f1.x), f64::from(f1.y), f64::from(f1.z));
                        let torque = arm.cross(f1);
                        if let Some(j) = jac {
                            let w = [f1.x, f1.y, f1.z, torque.x, torque.y, torque.z];
                            for (t, &dof) in tau.iter_mut().zip(&self.dofs) {
                                if dof < j.ncols() {
                                    for (r, wr) in w.iter().enumerate() {
                                        *t += f64::from(j[(r, dof)]) * f64::from(*wr);
                                    }
                                }
                            }
                        }
                    }
                }
            }
        }
        (force, tau)
    }
}
