//! The rapier3d world: the table, the LWA3 as a multibody built from the [`RobotModel`], the
//! scenario's boxes and hinges.
//!
//! # Layout
//! - this file: [`Sim`] (construction in a fixed order, state, truth accessors) and the collision
//!   groups;
//! - `config`: [`SimConfig`] and [`TableFriction`];
//! - `multibody`: the arm (links, joints, servo motors, the pusher's colliders);
//! - `objects`: the table, the boxes with their support points and side cuboids, the hinges;
//! - `step`: one physics step (servo set-points, knocks, the planar friction around rapier's
//!   step, joint efforts);
//! - `contacts`: reading rapier's contacts (support loads, the pusher's contacts and their
//!   generalized forces);
//! - `convert`: nalgebra `f64` to rapier `f32`.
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
//!   That is the default layout; a box's scenario key `support` ([`SupportKind`]) stands it on
//!   other points instead: four near its corners, a ring of 12 along its edges, or 4 to 9 seeded
//!   random points, each sphere at most 2 mm and 5 % of the shorter side in radius, its lowest
//!   point on the bottom face. Alike supports share the weight and a push's tipping moment as
//!   equal linear springs would (a plane of loads through the points), so a layout whose points
//!   are not centred and symmetric carries unequal loads: a different pressure distribution.
//!   Nothing else depends on the layout: the friction solve below takes each support's load from
//!   rapier's contacts, wherever the supports are.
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
//! faster than Coulomb friction over its supports says. Measured (`docs/planner-notes.md`: a
//! frictionless push of a 12 x 5 cm box at 0.2 on its short face, 11 mm off centre, against the
//! Coulomb model of its 16 supports with the push's load shift, along the pusher's measured
//! path): after 2.5 s of contact rapier's friction ends 5.7 degrees from that model, the planar
//! solve 0.07 degree and 0.14 mm. [`TableFriction::Rapier`] keeps rapier's friction for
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

mod config;
mod contacts;
mod convert;
mod multibody;
mod objects;
mod step;

use nalgebra::{DMatrix, Vector3};
use rapier3d::math::Vector;
use rapier3d::prelude::{
    ColliderHandle, FrictionModel, Group, InteractionGroups, InteractionTestMode, MultibodyIndex,
    PhysicsWorld, RigidBodyHandle,
};
use slp_control::RobotModel;
use slp_hal::{
    ArmInfo, ArmState, Clock, CommandModes, JointVec, N_JOINTS, PlanarPose, SimClock, TimestampNs,
};

pub use config::{SimConfig, TableFriction};

use crate::SimError;
use crate::scenario::Scenario;
#[cfg(doc)]
use crate::support::SupportKind;
use contacts::normal_impulse_n_s;
use objects::SimBox;

/// Friction coefficient of the table and of the pusher-side box cuboids; combined with `Min`, it
/// lets the other collider's coefficient through unchanged (any scenario friction is <= 2).
pub const TABLE_FRICTION: f64 = 10.0;

/// Height by which a box's side cuboids are raised above its bottom face, so only the support
/// spheres touch the table, metres.
pub const SIDE_LIFT_M: f64 = 0.001;

/// Largest radius of a support sphere, metres.
pub const SUPPORT_SPHERE_RADIUS_M: f64 = 0.002;

// Collision groups: what touches what is in the module docs' contact layout.
const G_TABLE: Group = Group::GROUP_1;
const G_SUPPORT: Group = Group::GROUP_2;
const G_BOX_SIDE: Group = Group::GROUP_3;
const G_BOX_PUSH: Group = Group::GROUP_4;
const G_PUSHER: Group = Group::GROUP_5;
const G_STEM: Group = Group::GROUP_6;

/// Collision groups of a collider: a member of `member`, touching only members of `filter`.
fn groups(member: Group, filter: Group) -> InteractionGroups {
    InteractionGroups::new(member, filter, InteractionTestMode::And)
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
    /// The world is built in a fixed order, which fixes rapier's handles and its solver's
    /// order: the arm (base, links and joints, pusher sphere and stem), the table, each box
    /// (body, supports, side cuboids) in scenario order, then the hinges.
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
        check_initial_joints(model, q_initial)?;
        let dt_s = 1.0 / cfg.rate_hz;
        let mut world = physics_world(cfg, dt_s);
        let arm =
            multibody::insert_arm(&mut world, model, scenario.pusher.radius_m, cfg, q_initial)?;
        objects::insert_table(&mut world);
        let mut boxes = Vec::with_capacity(scenario.boxes.len());
        for (bi, b) in scenario.boxes.iter().enumerate() {
            boxes.push(objects::insert_box(&mut world, cfg, bi, b)?);
        }
        objects::insert_hinges(&mut world, scenario, &boxes)?;

        let info = ArmInfo {
            joint_names: model.joint_names(),
            limits: model.limits,
            command_modes: CommandModes {
                velocity: true,
                position: false,
            },
            control_rate_hz: cfg.rate_hz,
            acceleration_max_rad_s2: None,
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
            multibody: arm.multibody,
            link_ids: arm.link_ids,
            dofs: arm.dofs,
            link_bodies: arm.link_bodies,
            pusher_collider: arm.pusher_collider,
            pusher_in_flange: arm.pusher_in_flange,
            boxes,
            q_ref,
            stiffness: arm.stiffness,
            damping: arm.damping,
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
    /// breadth), metres: those of its scenario `support` ([`SupportKind::points_body`]), for the
    /// default the centres of `n x n` equal cells of the bottom face, each carrying an equal
    /// share of the weight. Empty for an out-of-range index. Allocates.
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
}

/// Every initial joint angle finite and within the model's limits.
fn check_initial_joints(model: &RobotModel, q_initial: &JointVec) -> Result<(), SimError> {
    for i in 0..N_JOINTS {
        let q = q_initial[i];
        if !(q.is_finite() && q >= model.limits.pos_min_rad[i] && q <= model.limits.pos_max_rad[i])
        {
            return Err(SimError::BadInitialJoint { joint: i, value: q });
        }
    }
    Ok(())
}

/// An empty rapier world with gravity and `cfg`'s integration parameters.
fn physics_world(cfg: &SimConfig, dt_s: f64) -> PhysicsWorld {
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
    world
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use rapier3d::prelude::CoefficientCombineRule;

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
