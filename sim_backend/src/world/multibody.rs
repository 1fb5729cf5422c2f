//! The LWA3 as a rapier multibody built from the [`RobotModel`]: a fixed base, one dynamic body
//! per link with the URDF mass and inertia (the last link also carries the pusher link's),
//! revolute multibody joints with the URDF limits driven like the modules' velocity mode, the
//! pusher's colliders on the last link, and the multibody set to the initial joint angles.

use nalgebra::{Isometry3, Matrix3, UnitQuaternion, Vector3};
use rapier3d::math::Vector;
use rapier3d::prelude::{
    CoefficientCombineRule, ColliderBuilder, ColliderHandle, GenericJoint, GenericJointBuilder,
    JointAxesMask, JointAxis, MassProperties, MotorModel, MultibodyIndex, PhysicsWorld,
    RigidBodyBuilder, RigidBodyHandle,
};
use slp_control::RobotModel;
use slp_hal::{JointVec, N_JOINTS};

use super::convert::{mat3, pose, v3};
use super::{G_BOX_PUSH, G_PUSHER, G_STEM, G_TABLE, SimConfig, TableFriction, groups};
use crate::SimError;

/// The arm's handles in the world and its servo gains.
pub(super) struct ArmBodies {
    /// The multibody holding the links.
    pub(super) multibody: MultibodyIndex,
    /// Multibody link id of joint `i`'s child link.
    pub(super) link_ids: [usize; N_JOINTS],
    /// Generalized-coordinate index (dof) of joint `i`.
    pub(super) dofs: [usize; N_JOINTS],
    /// The link bodies, by joint (joint `i`'s child link).
    pub(super) link_bodies: [RigidBodyHandle; N_JOINTS],
    /// The pusher sphere.
    pub(super) pusher_collider: ColliderHandle,
    /// The pusher sphere's centre in the last link's frame.
    pub(super) pusher_in_flange: Vector,
    /// Motor stiffness, `omega^2` (acceleration-based).
    pub(super) stiffness: f32,
    /// Motor damping, `2 omega`.
    pub(super) damping: f32,
}

/// Inserts the arm at `q_initial` (zero velocity): the base and the links with their joints in
/// chain order, then the pusher's sphere (radius `pusher_radius_m`) and stem.
///
/// # Errors
/// [`SimError::Multibody`] when rapier refuses a joint or the multibody does not come out with
/// one dof per joint.
pub(super) fn insert_arm(
    world: &mut PhysicsWorld,
    model: &RobotModel,
    pusher_radius_m: f64,
    cfg: &SimConfig,
    q_initial: &JointVec,
) -> Result<ArmBodies, SimError> {
    let omega = 2.0 * core::f64::consts::PI * cfg.servo_bandwidth_hz;
    let stiffness = (omega * omega) as f32;
    let damping = (2.0 * omega) as f32;
    let link_bodies = insert_links(world, model, q_initial, stiffness, damping)?;
    let last = link_bodies[N_JOINTS - 1];
    let pusher_in_flange = v3(&model.pusher.t_flange_pusher.translation.vector);
    let pusher_collider = insert_pusher(world, model, pusher_radius_m, cfg, last);
    let (multibody, link_ids, dofs) = set_joint_coordinates(world, &link_bodies, q_initial)?;
    Ok(ArmBodies {
        multibody,
        link_ids,
        dofs,
        link_bodies,
        pusher_collider,
        pusher_in_flange,
        stiffness,
        damping,
    })
}

/// The fixed base and one dynamic body per link at its frame for `q_initial` (by the model's
/// own chain), each joined to its parent by a multibody joint.
fn insert_links(
    world: &mut PhysicsWorld,
    model: &RobotModel,
    q_initial: &JointVec,
    stiffness: f32,
    damping: f32,
) -> Result<[RigidBodyHandle; N_JOINTS], SimError> {
    let base = world.insert_body(RigidBodyBuilder::fixed());
    let mut t_world_link = Isometry3::identity();
    let mut parent = base;
    let mut link_bodies = [base; N_JOINTS];
    for i in 0..N_JOINTS {
        let j = &model.joints[i];
        t_world_link = t_world_link
            * j.t_parent_joint
            * UnitQuaternion::from_axis_angle(&j.axis, q_initial[i]);
        let body = world.insert_body(
            RigidBodyBuilder::dynamic()
                .pose(pose(&t_world_link))
                .additional_mass_properties(link_inertial(model, i).mass_properties())
                .can_sleep(false),
        );
        link_bodies[i] = body;
        let joint = link_joint(model, i, q_initial[i], stiffness, damping);
        world
            .insert_multibody_joint(parent, body, joint)
            .ok_or(SimError::Multibody { joint: i })?;
        parent = body;
    }
    Ok(link_bodies)
}

/// The inertial of joint `i`'s child link; the last link's includes the pusher link's.
fn link_inertial(model: &RobotModel, i: usize) -> Inertial {
    let link = &model.links[i + 1];
    let inertial = Inertial::from_link(&link.t_link_com, link.mass_kg, &link.inertia_kg_m2);
    if i != N_JOINTS - 1 {
        return inertial;
    }
    let p = &model.pusher.inertia;
    let t_flange_com = model.pusher.t_flange_pusher * p.t_link_com;
    inertial.combine(&Inertial::from_link(
        &t_flange_com,
        p.mass_kg,
        &p.inertia_kg_m2,
    ))
}

/// Joint `i` as a revolute multibody joint about the URDF axis with the URDF limits, its motor
/// holding `q_initial_rad` with the servo's gains, torque saturated at the effort limit.
fn link_joint(
    model: &RobotModel,
    i: usize,
    q_initial_rad: f64,
    stiffness: f32,
    damping: f32,
) -> GenericJoint {
    let j = &model.joints[i];
    let r_a = axis_rotation(j.axis.as_ref());
    let frame1 = Isometry3::from_parts(
        j.t_parent_joint.translation,
        j.t_parent_joint.rotation * r_a,
    );
    let frame2 = Isometry3::from_parts(nalgebra::Translation3::identity(), r_a);
    GenericJointBuilder::new(JointAxesMask::LOCKED_REVOLUTE_AXES)
        .local_frame1(pose(&frame1))
        .local_frame2(pose(&frame2))
        .limits(
            JointAxis::AngX,
            [
                model.limits.pos_min_rad[i] as f32,
                model.limits.pos_max_rad[i] as f32,
            ],
        )
        .motor_model(JointAxis::AngX, MotorModel::AccelerationBased)
        .set_motor(
            JointAxis::AngX,
            q_initial_rad as f32,
            0.0,
            stiffness,
            damping,
        )
        .motor_max_force(JointAxis::AngX, model.limits.effort_max_nm[i] as f32)
        .contacts_enabled(false)
        .build()
}

/// The pusher's sphere and, when the URDF has one, its stem, on the last link `last`. Returns
/// the sphere's handle.
fn insert_pusher(
    world: &mut PhysicsWorld,
    model: &RobotModel,
    pusher_radius_m: f64,
    cfg: &SimConfig,
    last: RigidBodyHandle,
) -> ColliderHandle {
    let t_flange_pusher = model.pusher.t_flange_pusher;
    // With the planar solve the pusher's friction on a box is slp's too (in the plane of
    // the table, `friction::PusherConstraint`): rapier's pusher contacts are frictionless.
    let pusher_friction = match cfg.table_friction {
        TableFriction::Planar => 0.0,
        TableFriction::Rapier => cfg.pusher_box_friction as f32,
    };
    let pusher_collider = world.insert_collider(
        ColliderBuilder::ball(pusher_radius_m as f32)
            .position(pose(&t_flange_pusher))
            .density(0.0)
            .friction(pusher_friction)
            .friction_combine_rule(CoefficientCombineRule::Min)
            .collision_groups(groups(G_PUSHER, G_TABLE | G_BOX_PUSH)),
        Some(last),
    );
    if let Some(stem) = &model.pusher.stem {
        // parry's cylinder axis is local y; the URDF's is local z.
        let y_to_z =
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), core::f64::consts::FRAC_PI_2);
        let t = t_flange_pusher * stem.t_pusher_stem * y_to_z;
        world.insert_collider(
            ColliderBuilder::cylinder((0.5 * stem.length_m) as f32, stem.radius_m as f32)
                .position(pose(&t))
                .density(0.0)
                .friction(pusher_friction)
                .friction_combine_rule(CoefficientCombineRule::Min)
                .collision_groups(groups(G_STEM, G_BOX_PUSH)),
            Some(last),
        );
    }
    pusher_collider
}

/// The multibody's bookkeeping (its index, each joint's link id and dof), then a teleport to
/// `q_initial` in joint coordinates at zero velocity.
///
/// # Errors
/// [`SimError::Multibody`] when a link is not part of the multibody or the multibody does not
/// have exactly one dof per joint.
fn set_joint_coordinates(
    world: &mut PhysicsWorld,
    link_bodies: &[RigidBodyHandle; N_JOINTS],
    q_initial: &JointVec,
) -> Result<(MultibodyIndex, [usize; N_JOINTS], [usize; N_JOINTS]), SimError> {
    let last = link_bodies[N_JOINTS - 1];
    let link_id = world
        .multibody_joints
        .rigid_body_link(last)
        .copied()
        .ok_or(SimError::Multibody {
            joint: N_JOINTS - 1,
        })?;
    let multibody = link_id.multibody;
    let mut link_ids = [0; N_JOINTS];
    for (i, b) in link_bodies.iter().enumerate() {
        link_ids[i] = world
            .multibody_joints
            .rigid_body_link(*b)
            .map(|l| l.id)
            .ok_or(SimError::Multibody { joint: i })?;
    }
    let mut dofs = [0; N_JOINTS];
    let mb = world
        .multibody_joints
        .get_multibody_mut(multibody)
        .ok_or(SimError::Multibody { joint: 0 })?;
    // Collapses the fixed root's free joint so the multibody has exactly 7 dofs.
    mb.forward_kinematics(&world.bodies, true);
    if mb.ndofs() != N_JOINTS {
        return Err(SimError::Multibody { joint: 0 });
    }
    let mut disp = [0.0f32; N_JOINTS];
    for i in 0..N_JOINTS {
        let l = mb
            .link(link_ids[i])
            .ok_or(SimError::Multibody { joint: i })?;
        dofs[i] = l.assembly_id();
        if dofs[i] >= N_JOINTS {
            return Err(SimError::Multibody { joint: i });
        }
        disp[dofs[i]] = q_initial[i] as f32;
    }
    mb.apply_displacements(&disp);
    mb.generalized_velocity_mut().fill(0.0);
    // No passive joint damping: the servo is the only joint torque.
    mb.damping_mut().fill(0.0);
    mb.forward_kinematics(&world.bodies, false);
    mb.update_rigid_bodies(&mut world.bodies, false);
    Ok((multibody, link_ids, dofs))
}

/// Mass, com (in the body frame) and inertia about the com in body axes.
struct Inertial {
    mass: f64,
    com: Vector3<f64>,
    inertia: Matrix3<f64>,
}

impl Inertial {
    fn from_link(t_body_com: &Isometry3<f64>, mass: f64, inertia_com: &Matrix3<f64>) -> Self {
        let r = t_body_com.rotation.to_rotation_matrix();
        Self {
            mass,
            com: t_body_com.translation.vector,
            inertia: r.matrix() * inertia_com * r.matrix().transpose(),
        }
    }

    /// The sum of two rigidly joined bodies (parallel axis theorem).
    fn combine(&self, other: &Self) -> Self {
        let mass = self.mass + other.mass;
        if mass <= 0.0 {
            return Self {
                mass: 0.0,
                com: Vector3::zeros(),
                inertia: Matrix3::zeros(),
            };
        }
        let com = (self.com * self.mass + other.com * other.mass) / mass;
        let shifted = |p: &Self| {
            let d = p.com - com;
            p.inertia + (Matrix3::identity() * d.norm_squared() - d * d.transpose()) * p.mass
        };
        Self {
            mass,
            com,
            inertia: shifted(self) + shifted(other),
        }
    }

    fn mass_properties(&self) -> MassProperties {
        // rapier needs a non-zero mass for a dynamic multibody link.
        let mass = self.mass.max(1e-3);
        let inertia = if self.inertia.trace() > 0.0 {
            self.inertia
        } else {
            Matrix3::identity() * 1e-6
        };
        MassProperties::with_inertia_matrix(v3(&self.com), mass as f32, mat3(&inertia))
    }
}

fn axis_rotation(axis: &Vector3<f64>) -> UnitQuaternion<f64> {
    // The rotation taking rapier's joint axis (local X) to the URDF axis.
    UnitQuaternion::rotation_between(&Vector3::x(), axis).unwrap_or_else(|| {
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), core::f64::consts::PI)
    })
}
