//! The rapier3d world: the table, the LWA3 as a multibody built from the [`RobotModel`], the
//! scenario's boxes and hinges.
//!
//! # Numbers
//! rapier3d is built here in its default single precision (`f32`); its public math is glam (via
//! parry). slp's math stays in nalgebra `f64`: this module converts at its boundary and nowhere
//! else. Joint angles read back are therefore `f32` values widened to `f64` (resolution about
//! 2.4e-7 rad at pi).
//!
//! # Contact layout of a box
//! Each box is one dynamic body carrying three kinds of collider, separated by collision groups:
//! - **support points**: an `n x n` grid ([`SimConfig::support_grid`], default 4) of 2 mm
//!   spheres whose lowest points lie on the box's bottom face, at the centres of `n x n` equal
//!   cells of the footprint. They are the only part of a box that touches the table. Equal cells
//!   give equal weights, so the grid is the midpoint-rule quadrature of a uniform pressure
//!   distribution: the Coulomb model the planner uses with the same points
//!   ([`Sim::support_points_body`]) sees the same friction force and moment. 4 x 4 is chosen
//!   because the frictional moment of a uniform square patch (the mean of |r|) is within about
//!   2 % of the continuous value (3 x 3: about 5 %; 5 x 5: about 1 %), while 16 contacts a box
//!   keeps three boxes at 48 table contacts; support never collapses to the four corners. The
//!   weights are equal only because each box's roll and pitch inertia is scaled up
//!   ([`SimConfig::tilt_inertia_scale`]): rapier's soft contacts share a load by effective mass.
//! - **side cuboid for boxes**: the box raised by 1 mm (so it never touches the table), colliding
//!   only with other boxes' side cuboids.
//! - **side cuboid for the pusher**: the same cuboid again, colliding only with the pusher
//!   sphere and stem. A second collider lets box-box and pusher-box friction differ.
//!
//! # Friction
//! rapier combines two colliders' coefficients with the higher-priority rule of the two
//! (`Average < Min < Multiply < Max`). The table and the pusher-side cuboids use [`TABLE_FRICTION`]
//! (a high coefficient) with `Min`; the pusher sphere and stem carry
//! [`SimConfig::pusher_box_friction`], the box-box cuboids [`SimConfig::box_box_friction`]. Hence
//! pusher-box = `pusher_box_friction`, box-box = `Average(bb, bb)` = `box_box_friction`, with
//! rapier's `FrictionModel::Coulomb` (one friction cone per contact point). Restitution is 0.
//!
//! **Box-table friction** is the box's scenario `friction`, applied by slp's own planar solve
//! ([`TableFriction::Planar`], the default): the support spheres carry friction 0 (so rapier's
//! table contacts are frictionless), and around each rapier step the friction of the box's
//! supports is solved for the box as a whole (`friction` module: the twist of maximal
//! dissipation, each sliding support's friction `mu N_i` exactly against its slip, `N_i` the
//! support's normal force from rapier's contacts, so a push's load shift is in it). Why not
//! rapier's: at each contact rapier caps the impulse that would stop the point, so a sliding
//! point's friction opposes its slip weighted by the point's effective mass, not its slip.
//! Through the yaw inertia that mass is anisotropic away from the centre (at a 12 x 5 cm box's
//! corner its inverse is 2.5 against 6.1 per kg), and a box that slides while it turns turned
//! faster than Coulomb friction over its supports says. Measured (`planner/NOTES.md`, fifteenth
//! session; a frictionless push of a 12 x 5 cm box at 0.2 on its short face, 11 mm off centre,
//! against the Coulomb model of its 16 supports with the push's load shift, along the pusher's
//! measured path): after 2.5 s of contact rapier's friction ends 5.7 degrees from that model,
//! the planar solve 0.07 degree and 0.14 mm (0.4 degree and 0.9 mm while rapier still recycled
//! contacts, below). [`TableFriction::Rapier`] keeps rapier's friction for
//! comparison. With the planar solve a box sliding to rest stops within 0.01 mm of
//! `v^2 / (2 mu g)` and a spinning one within 0.05 % of the Coulomb angle (`sim_physics`).
//! While the pusher pushes a box, its contact is a constraint of that box's friction solve
//! (`friction::PusherConstraint`), so the friction is the one of the motion the push allows.
//!
//! **The pusher's friction on a box** is in the same solve, in the table's plane: rapier's
//! pusher contacts are frictionless (they give the normal force), and the solve adds the
//! pusher's Coulomb friction along the face (at most [`SimConfig::pusher_box_friction`] times
//! the contact's normal impulse, against the box's slip on the pusher, or sticking below it),
//! applied to the box at the contact point. Why not rapier's: its 3-D cone at the pusher is
//! statically indeterminate under a push's tipping moment, and its solver filled the cone
//! vertically (0.15 N up on a 0.755 N push, all through the push), which lifted the box at the
//! pushed face and left no horizontal friction. A stiff pusher that holds its height does not
//! slide vertically on the face, so it carries no vertical friction. The friction's reaction on
//! the arm is in the joint efforts (`J^T f`, as a servo holding its path against it would
//! carry it), not applied to the multibody: applied as a force on the pusher link, rapier let
//! the arm fall up to 18 mm behind its path under 0.2 N. Measured against the planner's
//! load-shifted Coulomb model with the same pusher friction along the pusher's measured path:
//! within 0.4 mm and 0.4 degree (`tests/learn_accuracy.rs`).
//!
//! **Contacts are determined afresh every step** (rapier's contact recycling is off): recycled
//! contacts keep their normals frozen in world space while a box turns by up to about 11
//! degrees, which tilted the pusher's force on a turning box by up to 4 degrees off the face's
//! normal.
//!
//! # Arm
//! Base fixed at the world origin; link `i` is a dynamic body at the model's link frame, with the
//! URDF mass and inertia (link 7 also carries the pusher link's). Joints are revolute multibody
//! joints with the URDF limits. Each joint is driven like an LWA3 module in velocity mode: the
//! module integrates the velocity command into a set-point `q_ref` and servoes to it (rapier
//! motor: target velocity = command, target position = `q_ref`, acceleration-based gains
//! `omega^2` and `2 omega` with `omega = 2 pi servo_bandwidth_hz`, torque saturated at the URDF
//! effort limit). `q_ref` is kept within [`SimConfig::max_following_error_rad`] of the measured
//! angle (anti-windup, like the module's following-error window) and within the joint limits.
//! Only the pusher link has colliders (sphere, radius from the scenario, and the URDF stem); the
//! arm's other links collide with nothing.

use nalgebra::{DMatrix, Isometry3, Matrix3, SMatrix, UnitQuaternion, Vector3};
use rapier3d::math::{Pose, Rotation, Vector};
use rapier3d::prelude::{
    CoefficientCombineRule, ColliderBuilder, ColliderHandle, FrictionModel, GenericJointBuilder,
    Group, InteractionGroups, InteractionTestMode, JointAxesMask, JointAxis, MassProperties,
    MotorModel, MultibodyIndex, PhysicsWorld, RevoluteJointBuilder, RigidBodyBuilder,
    RigidBodyHandle,
};
use slp_control::RobotModel;
use slp_hal::{
    ArmInfo, ArmState, Clock, CommandModes, JointVec, N_JOINTS, PlanarPose, SimClock, TimestampNs,
};

use crate::SimError;
use crate::scenario::Scenario;

/// Friction coefficient of the table and of the pusher-side box cuboids; combined with `Min`, it
/// lets the other collider's coefficient through unchanged (any scenario friction is <= 2).
pub const TABLE_FRICTION: f64 = 10.0;

/// Height by which a box's side cuboids are raised above its bottom face, so only the support
/// spheres touch the table, metres.
pub const SIDE_LIFT_M: f64 = 0.001;

/// Slip speed below which a box counts as at rest for the planar table friction, m/s (0.1 um
/// per second: 0.04 mm over a 400 s mission at most).
const REST_SLIP_M_S: f64 = 1e-7;

/// Largest radius of a support sphere, metres.
pub const SUPPORT_SPHERE_RADIUS_M: f64 = 0.002;

const G_TABLE: Group = Group::GROUP_1;
const G_SUPPORT: Group = Group::GROUP_2;
const G_BOX_SIDE: Group = Group::GROUP_3;
const G_BOX_PUSH: Group = Group::GROUP_4;
const G_PUSHER: Group = Group::GROUP_5;
const G_STEM: Group = Group::GROUP_6;

fn groups(member: Group, filter: Group) -> InteractionGroups {
    InteractionGroups::new(member, filter, InteractionTestMode::And)
}

/// Simulator settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimConfig {
    /// Physics and control rate, Hz. One control tick is one physics step. Default 1000.
    pub rate_hz: f64,
    /// Effective Coulomb coefficient between the pusher (sphere and stem) and a box. Default 0.2:
    /// a smooth steel or plastic ball on cardboard or wood is about 0.2 to 0.3; the planner's
    /// push model assumes this is known and small. With [`TableFriction::Planar`] it acts in the
    /// plane of the table only (along the face, in the planar solve); with
    /// [`TableFriction::Rapier`] it is rapier's 3-D cone.
    pub pusher_box_friction: f64,
    /// Effective Coulomb coefficient between two boxes. Default 0.3.
    pub box_box_friction: f64,
    /// Support points along each side of a box's bottom face (`n x n` in all). Default 4; see
    /// the module docs for why.
    pub support_grid: usize,
    /// rapier solver iterations (substeps) per step. Default 4.
    pub solver_iterations: usize,
    /// Bandwidth of each joint's servo, Hz: rapier acceleration-based gains `omega^2`, `2 omega`
    /// per joint. Default 200: the joints are coupled through the arm's mass matrix, so the
    /// slowest closed-loop mode is well below this (measured: a 0.3 rad/s step settles within
    /// 1 % in about 30 ms; at 50 Hz it rings at about 25 Hz for 100 ms).
    pub servo_bandwidth_hz: f64,
    /// Largest lead of a joint's integrated set-point over its measured angle, rad (anti-windup
    /// when a joint is blocked or saturated). Default 0.05.
    pub max_following_error_rad: f64,
    /// rapier's length unit, metres: scales its contact slop (0.5 % of it) and prediction
    /// distance (2 %). Default 0.1, so boxes sink at most about 0.5 mm into the table.
    pub length_unit_m: f64,
    /// Factor on each box's roll and pitch inertia (about its horizontal body axes; yaw keeps
    /// the solid box's). Default 1000. rapier's soft contacts act like springs whose stiffness
    /// is proportional to each contact's effective mass, and a support point's vertical
    /// effective mass falls with its distance from the centre through the roll and pitch
    /// inertia. With the solid box's inertia (factor 1) a 12 x 5 cm box at rest carries 0.39 N
    /// on its four inner supports and 0.15 N on its corners instead of 0.245 N on each, so its
    /// frictional moment is too small: spun on the table it turns 17 % farther than Coulomb
    /// friction over its grid says. The coupling of a support's vertical effective mass through
    /// roll and pitch is at most `6 / factor` of `1/m` for any box (3 per axis, from the solid
    /// box's inertia), 0.6 % at 1000; the `sim_physics` tests' boxes then carry 0.244-0.249 N on
    /// every support. Only the
    /// tilting dynamics slow down: a box settles on its supports in about 0.2 s, and a push's
    /// tipping moment still shifts the load forward, fully within 0.1 s of contact (20 ms at
    /// factor 1; a 12 x 5 cm box at friction 0.8 pushed on its long face).
    pub tilt_inertia_scale: f64,
    /// Factor on each box's yaw inertia (about its vertical axis). Default 1: the solid box's,
    /// `m (l^2 + w^2) / 12`; a hollow box, or one whose load sits at its walls, has up to about
    /// 2.5 times that (0.4 for one loaded at its middle). A quasi-static push does not depend on
    /// it; inertia shows only in how a box coasts, is knocked and stops.
    pub yaw_inertia_scale: f64,
    /// Who computes the table's friction on the boxes. Default [`TableFriction::Planar`].
    pub table_friction: TableFriction,
}

/// How the table's Coulomb friction on a box's support points is computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TableFriction {
    /// slp's planar solve of each box's friction over its supports with maximal dissipation:
    /// each sliding support's friction is `mu N` against its slip (rapier's table contacts are
    /// frictionless). Half of a step's friction is applied before rapier's step and half after
    /// it, each with the last step's normal impulses, as impulses at the supports (so their
    /// tipping moment acts on the box too). The pose then moves with the mean of the velocities
    /// before and after the friction, which is exact for a box sliding to rest, and the pusher's
    /// contact, the other boxes' and the hinges, solved inside rapier's step, answer the first
    /// half within the step. Each half's friction is the one of the twist the pusher allows
    /// while it pushes the box (its velocity at the contact, along the contact normal, no less
    /// than the pusher's), so a pushed box moves as quasi-static Coulomb friction says whatever
    /// its inertia: taken at the free twist instead, a 4 cm box pushed 0.35 off centre turned
    /// 82.1-86.4 degrees in 5 cm over a sixteenfold range of yaw inertia, 83.2-83.5 with it.
    /// See the module docs.
    #[default]
    Planar,
    /// rapier's own friction at each support contact: it caps the impulse that would stop the
    /// point, so a sliding point's friction opposes its slip weighted by its effective mass
    /// (see the module docs). Kept to measure that against.
    Rapier,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            rate_hz: 1000.0,
            pusher_box_friction: 0.2,
            box_box_friction: 0.3,
            support_grid: 4,
            solver_iterations: 4,
            servo_bandwidth_hz: 200.0,
            max_following_error_rad: 0.05,
            length_unit_m: 0.1,
            tilt_inertia_scale: 1000.0,
            yaw_inertia_scale: 1.0,
            table_friction: TableFriction::Planar,
        }
    }
}

impl SimConfig {
    fn validate(&self) -> Result<(), SimError> {
        let bad = |field, value, expected| SimError::BadConfig {
            field,
            value,
            expected,
        };
        if !(self.rate_hz.is_finite() && self.rate_hz >= 10.0 && self.rate_hz <= 100_000.0) {
            return Err(bad("rate_hz", self.rate_hz, "in [10, 100000] Hz"));
        }
        for (field, v) in [
            ("pusher_box_friction", self.pusher_box_friction),
            ("box_box_friction", self.box_box_friction),
        ] {
            if !(v.is_finite() && (0.0..=2.0).contains(&v)) {
                return Err(bad(field, v, "in [0, 2]"));
            }
        }
        if !(1..=16).contains(&self.support_grid) {
            return Err(bad("support_grid", self.support_grid as f64, "in 1..=16"));
        }
        if !(1..=64).contains(&self.solver_iterations) {
            return Err(bad(
                "solver_iterations",
                self.solver_iterations as f64,
                "in 1..=64",
            ));
        }
        if !(self.servo_bandwidth_hz.is_finite() && self.servo_bandwidth_hz > 0.0) {
            return Err(bad(
                "servo_bandwidth_hz",
                self.servo_bandwidth_hz,
                "positive",
            ));
        }
        if !(self.max_following_error_rad.is_finite() && self.max_following_error_rad > 0.0) {
            return Err(bad(
                "max_following_error_rad",
                self.max_following_error_rad,
                "positive",
            ));
        }
        if !(self.length_unit_m.is_finite() && self.length_unit_m > 0.0) {
            return Err(bad("length_unit_m", self.length_unit_m, "positive"));
        }
        if !(self.tilt_inertia_scale.is_finite()
            && (1.0..=1.0e6).contains(&self.tilt_inertia_scale))
        {
            return Err(bad(
                "tilt_inertia_scale",
                self.tilt_inertia_scale,
                "in [1, 1e6]",
            ));
        }
        if !(self.yaw_inertia_scale.is_finite() && (0.1..=10.0).contains(&self.yaw_inertia_scale)) {
            return Err(bad(
                "yaw_inertia_scale",
                self.yaw_inertia_scale,
                "in [0.1, 10]",
            ));
        }
        Ok(())
    }
}

/// The normal impulse rapier's solver wrote back to the active contacts of `collider` in the
/// last step, N s (its substeps summed).
fn normal_impulse_n_s(world: &PhysicsWorld, collider: ColliderHandle) -> f64 {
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
fn pusher_constraint(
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

/// One simulated box.
#[derive(Debug, Clone)]
struct SimBox {
    body: RigidBodyHandle,
    support_body: Vec<[f64; 2]>,
    /// The support spheres, in `support_body` order.
    supports: Vec<ColliderHandle>,
    /// Box-table friction coefficient.
    mu: f64,
    mass_kg: f64,
    inertia_z_kg_m2: f64,
    /// Scratch for the planar friction solve, one entry per support (no allocation per step).
    scratch_offsets_m: Vec<[f64; 2]>,
    scratch_limits_n_s: Vec<f64>,
    scratch_impulses_n_s: Vec<[f64; 2]>,
    scratch_points: Vec<Vector>,
}

fn v3(v: &Vector3<f64>) -> Vector {
    Vector::new(v.x as f32, v.y as f32, v.z as f32)
}

fn rot(q: &UnitQuaternion<f64>) -> Rotation {
    Rotation::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32).normalize()
}

fn pose(t: &Isometry3<f64>) -> Pose {
    Pose::from_parts(v3(&t.translation.vector), rot(&t.rotation))
}

fn mat3(m: &Matrix3<f64>) -> rapier3d::math::Matrix {
    rapier3d::math::Matrix::from_cols(
        Vector::new(m[(0, 0)] as f32, m[(1, 0)] as f32, m[(2, 0)] as f32),
        Vector::new(m[(0, 1)] as f32, m[(1, 1)] as f32, m[(2, 1)] as f32),
        Vector::new(m[(0, 2)] as f32, m[(1, 2)] as f32, m[(2, 2)] as f32),
    )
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

/// The simulated world: table, arm and boxes, stepped in lockstep with the control loop.
///
/// # Real-time
/// [`Sim::step`], [`Sim::joint_state`] and the truth accessors that return fixed-size values do
/// not allocate in slp's code. rapier itself allocates inside its pipeline every step (it
/// re-creates the multibody's LU factorisation and solver workspaces): this is the simulator,
/// not the controller, and the cost is inside the measured step time.
///
/// # Determinism
/// Bodies, colliders and joints are inserted in a fixed order, rapier's hash maps use a fixed
/// hasher, rapier is built without its `parallel` feature, and no wall-clock time is read:
/// identical inputs give bit-identical states on the same build and machine.
pub struct Sim {
    world: PhysicsWorld,
    clock: SimClock,
    period_ns: TimestampNs,
    dt_s: f64,
    info: ArmInfo,
    multibody: MultibodyIndex,
    /// Multibody link id of joint `i`'s child link.
    link_ids: [usize; N_JOINTS],
    /// Generalized-coordinate index (dof) of joint `i`.
    dofs: [usize; N_JOINTS],
    link_bodies: [RigidBodyHandle; N_JOINTS],
    pusher_collider: ColliderHandle,
    pusher_in_flange: Vector,
    boxes: Vec<SimBox>,
    q_ref: [f64; N_JOINTS],
    stiffness: f32,
    damping: f32,
    max_following_error_rad: f64,
    /// Generalized velocities before the last step, indexed by dof.
    qd_before: [f32; N_JOINTS],
    /// Joint angles before the last step, by joint.
    q_before: [f64; N_JOINTS],
    /// Measured joint rates of the last step, by joint.
    qd_meas: [f64; N_JOINTS],
    effort_nm: [f64; N_JOINTS],
    scratch_minv: DMatrix<f32>,
    /// Scheduled knocks, sorted by time; `next_knock` is the first not yet applied.
    knocks: Vec<Knock>,
    next_knock: usize,
    table_friction: TableFriction,
    /// Pusher-box friction coefficient (applied by the planar solve with
    /// [`TableFriction::Planar`]).
    pusher_mu: f64,
    /// The pusher's friction on the boxes in the half step after rapier's, N s (world), and the
    /// contact point it acts at: counted in the next step.
    carry_impulse_n_s: Vector3<f64>,
    carry_point: Vector,
    /// The pusher's friction force on the boxes over the last step (world, N), and where.
    pusher_friction_n: Vector3<f64>,
    pusher_friction_point: Vector,
}

/// An unmodelled disturbance: at `at_ns` box `box_index` is given this planar velocity (a hand,
/// a cable, another robot knocking it), and then slides to rest on its own.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Knock {
    /// When, ns of simulated time.
    pub at_ns: TimestampNs,
    /// Which box (scenario order).
    pub box_index: usize,
    /// Its new velocity in the world frame, m/s.
    pub v_m_s: [f64; 2],
    /// Its new rate of turn, rad/s.
    pub omega_rad_s: f64,
}

impl core::fmt::Debug for Sim {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Sim")
            .field("time_ns", &self.time_ns())
            .field("period_ns", &self.period_ns)
            .field("num_boxes", &self.boxes.len())
            .finish_non_exhaustive()
    }
}

impl Sim {
    /// Builds the world for `scenario` with the arm at `q_initial` (zero velocity).
    ///
    /// # Errors
    /// [`SimError::BadConfig`] for an out-of-range `cfg`, [`SimError::BadInitialJoint`] for a
    /// `q_initial` outside the limits, [`SimError::BadBox`] / [`SimError::BadHinge`] for a
    /// scenario the simulator cannot build, [`SimError::Multibody`] if rapier refuses a joint.
    pub fn new(
        model: &RobotModel,
        scenario: &Scenario,
        cfg: &SimConfig,
        q_initial: &JointVec,
    ) -> Result<Self, SimError> {
        cfg.validate()?;
        for i in 0..N_JOINTS {
            let q = q_initial[i];
            if !(q.is_finite()
                && q >= model.limits.pos_min_rad[i]
                && q <= model.limits.pos_max_rad[i])
            {
                return Err(SimError::BadInitialJoint { joint: i, value: q });
            }
        }
        let dt_s = 1.0 / cfg.rate_hz;
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::new(0.0, 0.0, -9.81);
        let ip = &mut world.integration_parameters;
        ip.dt = dt_s as f32;
        ip.num_solver_iterations = cfg.solver_iterations;
        ip.length_unit = cfg.length_unit_m as f32;
        ip.friction_model = FrictionModel::Coulomb;
        // Contact recycling keeps a pair's contact normals and points frozen in world space
        // until the pair has drifted by `normalized_contact_recycle_distance` (5 mm at the
        // default length unit) or a body has turned by about 11 degrees. A turning box's face
        // normal then lags its pose by up to 4 degrees: the pusher's force on it gets a
        // tangential part of about 5 % (with a frictionless pusher), and a 4 cm box pushed
        // 0.35 off centre turned 80.5 degrees instead of the 83.5 that Coulomb friction over
        // its supports says. Every pair is determined afresh each step.
        ip.contact_recycling = false;

        // --- The arm. Link frames at q_initial by the model's own chain.
        let omega = 2.0 * core::f64::consts::PI * cfg.servo_bandwidth_hz;
        let stiffness = (omega * omega) as f32;
        let damping = (2.0 * omega) as f32;
        let base = world.insert_body(RigidBodyBuilder::fixed());
        let mut t_world_link = Isometry3::identity();
        let mut parent = base;
        let mut link_bodies = [base; N_JOINTS];
        for i in 0..N_JOINTS {
            let j = &model.joints[i];
            t_world_link = t_world_link
                * j.t_parent_joint
                * UnitQuaternion::from_axis_angle(&j.axis, q_initial[i]);
            let link = &model.links[i + 1];
            let mut inertial =
                Inertial::from_link(&link.t_link_com, link.mass_kg, &link.inertia_kg_m2);
            if i == N_JOINTS - 1 {
                let p = &model.pusher.inertia;
                let t_flange_com = model.pusher.t_flange_pusher * p.t_link_com;
                inertial = inertial.combine(&Inertial::from_link(
                    &t_flange_com,
                    p.mass_kg,
                    &p.inertia_kg_m2,
                ));
            }
            let body = world.insert_body(
                RigidBodyBuilder::dynamic()
                    .pose(pose(&t_world_link))
                    .additional_mass_properties(inertial.mass_properties())
                    .can_sleep(false),
            );
            link_bodies[i] = body;
            let r_a = axis_rotation(j.axis.as_ref());
            let frame1 = Isometry3::from_parts(
                j.t_parent_joint.translation,
                j.t_parent_joint.rotation * r_a,
            );
            let frame2 = Isometry3::from_parts(nalgebra::Translation3::identity(), r_a);
            let joint = GenericJointBuilder::new(JointAxesMask::LOCKED_REVOLUTE_AXES)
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
                    q_initial[i] as f32,
                    0.0,
                    stiffness,
                    damping,
                )
                .motor_max_force(JointAxis::AngX, model.limits.effort_max_nm[i] as f32)
                .contacts_enabled(false)
                .build();
            world
                .insert_multibody_joint(parent, body, joint)
                .ok_or(SimError::Multibody { joint: i })?;
            parent = body;
        }
        let last = link_bodies[N_JOINTS - 1];
        let t_flange_pusher = model.pusher.t_flange_pusher;
        let pusher_in_flange = v3(&t_flange_pusher.translation.vector);
        // With the planar solve the pusher's friction on a box is slp's too (in the plane of
        // the table, `friction::PusherConstraint`): rapier's pusher contacts are frictionless.
        let pusher_friction = match cfg.table_friction {
            TableFriction::Planar => 0.0,
            TableFriction::Rapier => cfg.pusher_box_friction as f32,
        };
        let pusher_collider = world.insert_collider(
            ColliderBuilder::ball(scenario.pusher.radius_m as f32)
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

        // Multibody bookkeeping, then teleport to q_initial in joint coordinates.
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
        {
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
        }

        // --- The table: a large fixed slab whose top is z = 0.
        let table =
            world.insert_body(RigidBodyBuilder::fixed().translation(Vector::new(0.0, 0.0, -0.05)));
        world.insert_collider(
            ColliderBuilder::cuboid(5.0, 5.0, 0.05)
                .friction(TABLE_FRICTION as f32)
                .friction_combine_rule(CoefficientCombineRule::Min)
                .collision_groups(groups(G_TABLE, G_SUPPORT | G_PUSHER)),
            Some(table),
        );

        // --- Boxes.
        let n = cfg.support_grid;
        let mut boxes = Vec::with_capacity(scenario.boxes.len());
        for (bi, b) in scenario.boxes.iter().enumerate() {
            let bad = |field, expected| SimError::BadBox {
                box_index: bi,
                field,
                expected,
            };
            let [l, w, h] = b.size_m;
            let usable = l.is_finite()
                && w.is_finite()
                && h.is_finite()
                && l > 0.0
                && w > 0.0
                && h > SIDE_LIFT_M + 1e-4;
            if !usable {
                return Err(bad("size", "finite, positive, height above 1.1 mm"));
            }
            if !(b.mass_kg.is_finite() && b.mass_kg > 0.0) {
                return Err(bad("mass", "finite and positive"));
            }
            if !(b.friction.is_finite() && b.friction > 0.0 && b.friction <= TABLE_FRICTION) {
                return Err(bad("friction", "in (0, 10]"));
            }
            if !b.start.is_finite() {
                return Err(bad("start", "finite"));
            }
            let m = b.mass_kg;
            // Roll and pitch inertia scaled (see `SimConfig::tilt_inertia_scale`), yaw by
            // `SimConfig::yaw_inertia_scale` (1: the solid box's).
            let k_tilt = cfg.tilt_inertia_scale;
            let i_yaw = cfg.yaw_inertia_scale * m * (l * l + w * w) / 12.0;
            let inertia = Vector::new(
                (k_tilt * m * (w * w + h * h) / 12.0) as f32,
                (k_tilt * m * (l * l + h * h) / 12.0) as f32,
                i_yaw as f32,
            );
            let body = world.insert_body(
                RigidBodyBuilder::dynamic()
                    .pose(Pose::from_parts(
                        Vector::new(b.start.x_m as f32, b.start.y_m as f32, (0.5 * h) as f32),
                        Rotation::from_rotation_z(b.start.theta_rad as f32),
                    ))
                    .additional_mass_properties(MassProperties::new(
                        Vector::ZERO,
                        m as f32,
                        inertia,
                    ))
                    .can_sleep(false),
            );
            let r_s = SUPPORT_SPHERE_RADIUS_M.min(0.5 * l.min(w) / n as f64);
            let mut support_body = Vec::with_capacity(n * n);
            let mut supports = Vec::with_capacity(n * n);
            // With the planar solve rapier's table contacts are frictionless (`Min` with 0).
            let support_friction = match cfg.table_friction {
                TableFriction::Planar => 0.0,
                TableFriction::Rapier => b.friction as f32,
            };
            for ix in 0..n {
                for iy in 0..n {
                    let x = ((ix as f64 + 0.5) / n as f64 - 0.5) * l;
                    let y = ((iy as f64 + 0.5) / n as f64 - 0.5) * w;
                    support_body.push([x, y]);
                    supports.push(
                        world.insert_collider(
                            ColliderBuilder::ball(r_s as f32)
                                .translation(Vector::new(
                                    x as f32,
                                    y as f32,
                                    (-0.5 * h + r_s) as f32,
                                ))
                                .density(0.0)
                                .friction(support_friction)
                                .friction_combine_rule(CoefficientCombineRule::Average)
                                .collision_groups(groups(G_SUPPORT, G_TABLE)),
                            Some(body),
                        ),
                    );
                }
            }
            let side_half = Vector::new(
                (0.5 * l) as f32,
                (0.5 * w) as f32,
                (0.5 * (h - SIDE_LIFT_M)) as f32,
            );
            let side_z = (0.5 * SIDE_LIFT_M) as f32;
            world.insert_collider(
                ColliderBuilder::cuboid(side_half.x, side_half.y, side_half.z)
                    .translation(Vector::new(0.0, 0.0, side_z))
                    .density(0.0)
                    .friction(cfg.box_box_friction as f32)
                    .friction_combine_rule(CoefficientCombineRule::Average)
                    .collision_groups(groups(G_BOX_SIDE, G_BOX_SIDE)),
                Some(body),
            );
            world.insert_collider(
                ColliderBuilder::cuboid(side_half.x, side_half.y, side_half.z)
                    .translation(Vector::new(0.0, 0.0, side_z))
                    .density(0.0)
                    .friction(TABLE_FRICTION as f32)
                    .friction_combine_rule(CoefficientCombineRule::Min)
                    .collision_groups(groups(G_BOX_PUSH, G_PUSHER | G_STEM)),
                Some(body),
            );
            let k = support_body.len();
            boxes.push(SimBox {
                body,
                support_body,
                supports,
                mu: b.friction,
                mass_kg: m,
                inertia_z_kg_m2: i_yaw,
                scratch_offsets_m: vec![[0.0; 2]; k],
                scratch_limits_n_s: vec![0.0; k],
                scratch_impulses_n_s: vec![[0.0; 2]; k],
                scratch_points: vec![Vector::ZERO; k],
            });
        }

        // --- Hinges: revolute impulse joints about world z at the anchor, at the height of the
        // lower box's centre; anchors expressed in each box's frame from the start poses.
        for (hi, hinge) in scenario.hinges.iter().enumerate() {
            let nb = scenario.boxes.len();
            let [a, b] = hinge.boxes;
            for idx in [a, b] {
                if idx >= nb {
                    return Err(SimError::BadHinge {
                        hinge: hi,
                        box_index: idx,
                        num_boxes: nb,
                    });
                }
            }
            if a == b {
                return Err(SimError::BadHinge {
                    hinge: hi,
                    box_index: b,
                    num_boxes: nb,
                });
            }
            let (sa, sb) = (&scenario.boxes[a], &scenario.boxes[b]);
            let z_world = 0.5 * sa.size_m[2].min(sb.size_m[2]);
            let pa = sa.start.inverse_transform_point(hinge.anchor_m);
            let pb = sb.start.inverse_transform_point(hinge.anchor_m);
            let joint = RevoluteJointBuilder::new(Vector::Z)
                .local_anchor1(Vector::new(
                    pa[0] as f32,
                    pa[1] as f32,
                    (z_world - 0.5 * sa.size_m[2]) as f32,
                ))
                .local_anchor2(Vector::new(
                    pb[0] as f32,
                    pb[1] as f32,
                    (z_world - 0.5 * sb.size_m[2]) as f32,
                ))
                .contacts_enabled(true);
            world.insert_impulse_joint(boxes[a].body, boxes[b].body, joint);
        }

        let info = ArmInfo {
            joint_names: model.joint_names(),
            limits: model.limits,
            command_modes: CommandModes {
                velocity: true,
                position: false,
            },
            control_rate_hz: cfg.rate_hz,
        };
        let period_ns = info.period_ns();
        let mut q_ref = [0.0; N_JOINTS];
        for (i, r) in q_ref.iter_mut().enumerate() {
            *r = q_initial[i];
        }
        Ok(Self {
            world,
            clock: SimClock::new(),
            period_ns,
            dt_s,
            info,
            multibody,
            link_ids,
            dofs,
            link_bodies,
            pusher_collider,
            pusher_in_flange,
            boxes,
            q_ref,
            stiffness,
            damping,
            max_following_error_rad: cfg.max_following_error_rad,
            qd_before: [0.0; N_JOINTS],
            q_before: q_ref,
            qd_meas: [0.0; N_JOINTS],
            effort_nm: [0.0; N_JOINTS],
            scratch_minv: DMatrix::zeros(N_JOINTS, N_JOINTS),
            knocks: Vec::new(),
            next_knock: 0,
            table_friction: cfg.table_friction,
            pusher_mu: cfg.pusher_box_friction,
            carry_impulse_n_s: Vector3::zeros(),
            carry_point: Vector::ZERO,
            pusher_friction_n: Vector3::zeros(),
            pusher_friction_point: Vector::ZERO,
        })
    }

    /// The arm's static facts (joint names, limits from the model, velocity mode only, the rate).
    #[must_use]
    pub fn info(&self) -> &ArmInfo {
        &self.info
    }

    /// The simulated clock; clones share the time, which advances by one period per step.
    #[must_use]
    pub fn clock(&self) -> SimClock {
        self.clock.clone()
    }

    /// Simulated time, nanoseconds since construction.
    #[must_use]
    pub fn time_ns(&self) -> TimestampNs {
        self.clock.now_ns()
    }

    /// The step period, nanoseconds (1e9 / rate, rounded).
    #[must_use]
    pub fn period_ns(&self) -> TimestampNs {
        self.period_ns
    }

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
                let p_n_s = normal_impulse_n_s(&self.world, c);
                b.scratch_offsets_m[k] = [f64::from(point.x - com.x), f64::from(point.y - com.y)];
                b.scratch_limits_n_s[k] = share * b.mu * p_n_s.max(0.0);
                b.scratch_points[k] = point;
            }
            let planar = crate::friction::PlanarBox {
                mass_kg: b.mass_kg,
                inertia_z_kg_m2: b.inertia_z_kg_m2,
                offsets_m: &b.scratch_offsets_m,
                limits_n_s: &b.scratch_limits_n_s,
            };
            let z_free = [f64::from(v0.x), f64::from(v0.y), f64::from(w0.z)];
            // A box at rest (every support slipping under REST_SLIP_M_S) is left alone: its
            // velocity is solver noise, kept below that bound by the solve whenever it grows
            // past it. Touching the body costs rapier a modified body in its next step.
            let slip_max = b.scratch_offsets_m.iter().fold(0.0f64, |m, r| {
                m.max((z_free[0] - z_free[2] * r[1]).hypot(z_free[1] + z_free[2] * r[0]))
            });
            if slip_max < REST_SLIP_M_S {
                continue;
            }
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

    /// Fills `out` with the joints' positions (rapier's multibody joint coordinates), velocities,
    /// efforts (both below) and the sim time.
    ///
    /// Velocity: the joint's rate over the last step, `(q+ - q-) / dt`, like an encoder-difference
    /// estimate on the modules. rapier's own generalized velocity after a step is the one left by
    /// its final stabilization pass, which under a stiff servo differs from the rate at which the
    /// joint actually moved by up to a few percent; the difference is what moved. Its resolution
    /// is the f32 angle resolution over dt (about 2.4e-4 rad/s near pi at 1 kHz). Zero before the
    /// first step (the arm starts at rest).
    ///
    /// Effort: the joint torque the joint constraints applied during the last step, computed
    /// from the multibody's equations of motion as `M(q) (qd+ - qd- - a_free dt) / dt`. It is the
    /// servo's torque (including holding the arm against gravity) plus a limit stop's when one
    /// is engaged, plus J^T f of the pusher's contacts: rapier does not expose the motor
    /// impulses of multibody joints. Zero before the first step.
    ///
    /// # Real-time
    /// No allocation.
    pub fn joint_state(&self, out: &mut ArmState) {
        out.stamp_ns = self.time_ns();
        let Some(mb) = self.world.multibody_joints.get_multibody(self.multibody) else {
            return;
        };
        for i in 0..N_JOINTS {
            if let Some(link) = mb.link(self.link_ids[i]) {
                out.q_rad[i] = f64::from(link.joint().coords()[3]);
            }
            out.qd_rad_s[i] = self.qd_meas[i];
            out.effort_nm[i] = self.effort_nm[i];
        }
    }

    /// Number of boxes.
    #[must_use]
    pub fn num_boxes(&self) -> usize {
        self.boxes.len()
    }

    /// Box `i`'s true planar pose (its centre's x, y and its yaw).
    ///
    /// # Panics
    /// When `i >= num_boxes()`, like slice indexing.
    #[must_use]
    pub fn box_pose(&self, i: usize) -> PlanarPose {
        let body = &self.world.bodies[self.boxes[i].body];
        let p = body.position();
        let q = p.rotation;
        let yaw = (2.0 * (q.w * q.z + q.x * q.y)).atan2(1.0 - 2.0 * (q.y * q.y + q.z * q.z));
        PlanarPose::new(
            f64::from(p.translation.x),
            f64::from(p.translation.y),
            f64::from(yaw),
        )
    }

    /// Every box's true pose, in scenario order. Allocates.
    #[must_use]
    pub fn box_poses(&self) -> Vec<PlanarPose> {
        (0..self.boxes.len()).map(|i| self.box_pose(i)).collect()
    }

    /// Box `i`'s centre height above the table, metres (truth; about half its height).
    ///
    /// # Panics
    /// When `i >= num_boxes()`.
    #[must_use]
    pub fn box_height_m(&self, i: usize) -> f64 {
        f64::from(
            self.world.bodies[self.boxes[i].body]
                .position()
                .translation
                .z,
        )
    }

    /// The angle between box `i`'s vertical axis and the world's, rad in `[0, pi]`: 0 while it
    /// stands on its bottom face, about `pi / 2` when it has fallen on a side (0 for an
    /// out-of-range index). Truth, for reports and tests.
    #[must_use]
    pub fn box_tilt_rad(&self, i: usize) -> f64 {
        self.boxes
            .get(i)
            .and_then(|b| self.world.bodies.get(b.body))
            .map_or(0.0, |body| {
                let up = body.position().rotation * Vector::Z;
                f64::from(up.z).clamp(-1.0, 1.0).acos()
            })
    }

    /// Sets box `i`'s planar velocity (world frame; m/s and rad/s), e.g. to start a slide in a
    /// test or a scenario set-up. Out-of-range indices are ignored.
    pub fn set_box_velocity(&mut self, i: usize, v_m_s: [f64; 2], omega_rad_s: f64) {
        let Some(b) = self.boxes.get(i) else {
            return;
        };
        if let Some(body) = self.world.bodies.get_mut(b.body) {
            body.set_linvel(Vector::new(v_m_s[0] as f32, v_m_s[1] as f32, 0.0), true);
            body.set_angvel(Vector::new(0.0, 0.0, omega_rad_s as f32), true);
        }
    }

    /// Schedules a [`Knock`]: applied at the start of the first step at or after its time (a
    /// time already past applies at the next step).
    ///
    /// # Errors
    /// [`SimError::BadConfig`] for a box index out of range or a non-finite velocity.
    pub fn schedule_knock(&mut self, knock: Knock) -> Result<(), SimError> {
        if knock.box_index >= self.boxes.len() {
            return Err(SimError::BadConfig {
                field: "knock.box_index",
                value: knock.box_index as f64,
                expected: "a box of the scenario",
            });
        }
        for (field, v) in [
            ("knock.v_x", knock.v_m_s[0]),
            ("knock.v_y", knock.v_m_s[1]),
            ("knock.omega", knock.omega_rad_s),
        ] {
            if !v.is_finite() {
                return Err(SimError::BadConfig {
                    field,
                    value: v,
                    expected: "a finite velocity",
                });
            }
        }
        let at = self.knocks[self.next_knock..].partition_point(|k| k.at_ns <= knock.at_ns);
        self.knocks.insert(self.next_knock + at, knock);
        Ok(())
    }

    /// Knocks applied so far (see [`Sim::schedule_knock`]).
    #[must_use]
    pub fn knocks_applied(&self) -> usize {
        self.next_knock
    }

    /// The support points of box `i` in its body frame (x along its length, y along its
    /// breadth), metres: the centres of `n x n` equal cells of the bottom face, each carrying an
    /// equal share of the weight. Empty for an out-of-range index. Allocates.
    #[must_use]
    pub fn support_points_body(&self, box_index: usize) -> Vec<[f64; 2]> {
        self.boxes
            .get(box_index)
            .map(|b| b.support_body.clone())
            .unwrap_or_default()
    }

    /// The pusher sphere's centre in the world frame, from rapier's own pose of the last link
    /// (a cross-check for slp's forward kinematics).
    #[must_use]
    pub fn pusher_position_world(&self) -> Vector3<f64> {
        let body = &self.world.bodies[self.link_bodies[N_JOINTS - 1]];
        let p = body.position() * self.pusher_in_flange;
        Vector3::new(f64::from(p.x), f64::from(p.y), f64::from(p.z))
    }

    /// The pusher sphere's radius as simulated, metres.
    #[must_use]
    pub fn pusher_radius_m(&self) -> f64 {
        self.world
            .colliders
            .get(self.pusher_collider)
            .and_then(|c| c.shape().as_ball().map(|b| f64::from(b.radius)))
            .unwrap_or(0.0)
    }

    /// Truth, for tests (no sensor measures it): the table's normal force on each support point
    /// of box `box_index` during the last step, N, each with the point's body position. Empty
    /// for a bad index.
    #[must_use]
    pub fn support_normal_forces_n(&self, box_index: usize) -> Vec<([f64; 2], f64)> {
        let Some(b) = self.boxes.get(box_index) else {
            return Vec::new();
        };
        let Some(body) = self.world.bodies.get(b.body) else {
            return Vec::new();
        };
        let dt = self.dt_s;
        let inv = body.position().inverse();
        let mut out = Vec::new();
        for &c in body.colliders() {
            let Some(col) = self.world.colliders.get(c) else {
                continue;
            };
            if col.shape().as_ball().is_none() {
                continue;
            }
            let centre = inv * col.position().translation;
            let n = normal_impulse_n_s(&self.world, c) / dt;
            out.push(([f64::from(centre.x), f64::from(centre.y)], n));
        }
        out
    }

    /// Truth, for tests (no sensor measures it): the total contact force the boxes exert on the
    /// pusher (sphere and stem) during the last step, world axes, N. Zero without contact.
    ///
    /// Read from rapier's narrow phase: the normal and friction impulses its solver wrote back to
    /// each active contact point of the pairs with the pusher's colliders, summed over the
    /// step's substeps and divided by the step. Friction impulses are in the tangent basis the
    /// solver builds from the contact normal (`orthonormal_vector` of the force direction).
    /// With [`TableFriction::Planar`] rapier's pusher contacts are frictionless and the
    /// pusher's friction is the planar solve's over the step (which the arm carries in its
    /// efforts, not in its motion: see the module docs).
    /// Contacts of the pusher with the table are not included (see [`Self::motor_effort_nm`]).
    ///
    /// # Real-time
    /// No allocation.
    #[must_use]
    pub fn pusher_contact_force_world(&self) -> [f64; 3] {
        let (f, _) = self.pusher_contacts(true);
        let f = f - self.pusher_friction_n;
        [f.x, f.y, f.z]
    }

    /// The joints' servo (motor) torques during the last step, N m, by joint: what an LWA3
    /// module's motor current measures, and what [`Self::joint_state`] reports as the effort
    /// (the multibody's reconstructed constraint torques minus the generalized force of all the
    /// pusher link's contacts, boxes and table, mapped through rapier's body Jacobian of the
    /// last link at each contact point). NaN when the reconstruction fails.
    ///
    /// # Real-time
    /// No allocation.
    #[must_use]
    pub fn motor_effort_nm(&self) -> JointVec {
        JointVec::from_fn(|i, _| self.effort_nm[i])
    }

    /// `J^T f` of the pusher's friction on the pusher (the opposite of its friction on the
    /// boxes over the last step, [`TableFriction::Planar`]), by joint. The planar solve applies
    /// that friction to the boxes only: the arm is a stiff position servo (it tracks its path
    /// within 0.03 mm against the push's own 0.75 N), so its reaction would hardly move the
    /// pusher, but a servo holding its path against it carries it in its torque, so the efforts
    /// (and a force estimate from them) include it. (Applied to the pusher link as a force,
    /// rapier's multibody let the arm fall up to 18 mm behind its path under 0.2 N:
    /// `planner/NOTES.md`, eighteenth session.)
    fn pusher_friction_torques(&self) -> [f64; N_JOINTS] {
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
    fn pusher_contacts(&self, boxes_only: bool) -> (Vector3<f64>, [f64; N_JOINTS]) {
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

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    type Coeff = (f32, CoefficientCombineRule, InteractionGroups);

    fn find(sim: &Sim, member: Group, parent: Option<RigidBodyHandle>) -> Coeff {
        sim.world
            .colliders
            .iter()
            .map(|(_, c)| c)
            .find(|c| {
                c.collision_groups().memberships == member
                    && (parent.is_none() || c.parent() == parent)
            })
            .map(|c| {
                (
                    c.friction(),
                    c.friction_combine_rule(),
                    c.collision_groups(),
                )
            })
            .unwrap()
    }

    /// rapier's own combination of two colliders' coefficients, and whether they interact.
    fn combine(a: Coeff, b: Coeff) -> Option<f32> {
        a.2.test(b.2)
            .then(|| CoefficientCombineRule::combine(a.0, b.0, a.1, b.1))
    }

    #[test]
    fn effective_friction_coefficients_are_the_configured_ones() {
        let sc = Scenario::builtin("three-boxes").unwrap();
        let cfg = SimConfig {
            pusher_box_friction: 0.23,
            box_box_friction: 0.31,
            ..SimConfig::default()
        };
        let sim = Sim::new(&RobotModel::lwa3().unwrap(), &sc, &cfg, &JointVec::zeros()).unwrap();
        let table = find(&sim, G_TABLE, None);
        let pusher = find(&sim, G_PUSHER, None);
        let stem = find(&sim, G_STEM, None);
        // rapier's pusher contacts are frictionless; the planar solve applies the pusher's.
        assert_eq!(combine(pusher, table), Some(0.0));
        assert_eq!(sim.pusher_mu, 0.23);
        assert_eq!(
            combine(stem, table),
            None,
            "the stem must not touch the table"
        );
        for (i, spec) in sc.boxes.iter().enumerate() {
            let body = Some(sim.boxes[i].body);
            let support = find(&sim, G_SUPPORT, body);
            let side = find(&sim, G_BOX_SIDE, body);
            let push = find(&sim, G_BOX_PUSH, body);
            // rapier's table contacts are frictionless; the planar solve applies the box's own.
            assert_eq!(combine(support, table), Some(0.0), "box {i}");
            assert_eq!(sim.boxes[i].mu, spec.friction, "box {i}");
            assert_eq!(combine(pusher, push), Some(0.0));
            assert_eq!(combine(stem, push), Some(0.0));
            assert_eq!(combine(side, table), None);
            assert_eq!(combine(push, table), None);
            assert_eq!(combine(support, pusher), None);
            assert_eq!(combine(side, pusher), None);
            for j in 0..sc.boxes.len() {
                let other = Some(sim.boxes[j].body);
                if j != i {
                    let side_j = find(&sim, G_BOX_SIDE, other);
                    assert_eq!(combine(side, side_j), Some(0.31));
                    assert_eq!(combine(support, find(&sim, G_SUPPORT, other)), None);
                    assert_eq!(combine(push, find(&sim, G_BOX_PUSH, other)), None);
                }
            }
        }
        let rapier_cfg = SimConfig {
            table_friction: TableFriction::Rapier,
            ..cfg
        };
        let sim_r = Sim::new(
            &RobotModel::lwa3().unwrap(),
            &sc,
            &rapier_cfg,
            &JointVec::zeros(),
        )
        .unwrap();
        let table_r = find(&sim_r, G_TABLE, None);
        let pusher_r = find(&sim_r, G_PUSHER, None);
        let stem_r = find(&sim_r, G_STEM, None);
        assert_eq!(combine(pusher_r, table_r), Some(0.23));
        for (i, spec) in sc.boxes.iter().enumerate() {
            let push = find(&sim_r, G_BOX_PUSH, Some(sim_r.boxes[i].body));
            assert_eq!(combine(pusher_r, push), Some(0.23));
            assert_eq!(combine(stem_r, push), Some(0.23));
            let support = find(&sim_r, G_SUPPORT, Some(sim_r.boxes[i].body));
            assert_eq!(
                combine(support, table_r),
                Some(spec.friction as f32),
                "box {i}"
            );
        }
        // Arm links other than the last carry no collider at all.
        for b in &sim.link_bodies[..N_JOINTS - 1] {
            assert!(sim.world.bodies[*b].colliders().is_empty());
        }
        assert_eq!(
            sim.world.bodies[sim.link_bodies[N_JOINTS - 1]]
                .colliders()
                .len(),
            2
        );
    }
}
