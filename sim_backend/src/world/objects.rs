//! What the arm pushes: the table, the scenario's boxes (each a dynamic body with its support
//! spheres and two side cuboids, see the `world` module docs) and the hinges between boxes.

use rapier3d::math::{Pose, Rotation, Vector};
use rapier3d::prelude::{
    CoefficientCombineRule, ColliderBuilder, ColliderHandle, MassProperties, PhysicsWorld,
    RevoluteJointBuilder, RigidBodyBuilder, RigidBodyHandle,
};

use super::{
    G_BOX_PUSH, G_BOX_SIDE, G_PUSHER, G_STEM, G_SUPPORT, G_TABLE, SIDE_LIFT_M,
    SUPPORT_SPHERE_RADIUS_M, SimConfig, TABLE_FRICTION, TableFriction, groups,
};
use crate::SimError;
use crate::scenario::{BoxSpec, Scenario};
use crate::support::{SUPPORT_EXTENT, SupportKind};

/// One simulated box.
#[derive(Debug, Clone)]
pub(super) struct SimBox {
    /// Its body.
    pub(super) body: RigidBodyHandle,
    /// Its support points in the body frame, metres.
    pub(super) support_body: Vec<[f64; 2]>,
    /// The support spheres, in `support_body` order.
    pub(super) supports: Vec<ColliderHandle>,
    /// Box-table friction coefficient.
    pub(super) mu: f64,
    /// Its mass, kg.
    pub(super) mass_kg: f64,
    /// Its yaw inertia about its centre, kg m^2 (as simulated, with the configured scale).
    pub(super) inertia_z_kg_m2: f64,
    /// Scratch for the planar friction solve, one entry per support (no allocation per step).
    pub(super) scratch_offsets_m: Vec<[f64; 2]>,
    pub(super) scratch_limits_n_s: Vec<f64>,
    pub(super) scratch_impulses_n_s: Vec<[f64; 2]>,
    pub(super) scratch_points: Vec<Vector>,
}

/// The table: a large fixed slab whose top is z = 0.
pub(super) fn insert_table(world: &mut PhysicsWorld) {
    let table =
        world.insert_body(RigidBodyBuilder::fixed().translation(Vector::new(0.0, 0.0, -0.05)));
    world.insert_collider(
        ColliderBuilder::cuboid(5.0, 5.0, 0.05)
            .friction(TABLE_FRICTION as f32)
            .friction_combine_rule(CoefficientCombineRule::Min)
            .collision_groups(groups(G_TABLE, G_SUPPORT | G_PUSHER)),
        Some(table),
    );
}

/// Box `bi` of the scenario, standing on the table at its start pose: its body, then its
/// support spheres, then its two side cuboids.
///
/// # Errors
/// [`SimError::BadBox`] for a size, mass, friction or start the simulator cannot build.
pub(super) fn insert_box(
    world: &mut PhysicsWorld,
    cfg: &SimConfig,
    bi: usize,
    b: &BoxSpec,
) -> Result<SimBox, SimError> {
    check_box(bi, b)?;
    let [l, w, h] = b.size_m;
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
            .additional_mass_properties(MassProperties::new(Vector::ZERO, m as f32, inertia))
            .can_sleep(false),
    );
    let (support_body, supports) = insert_supports(world, cfg, body, b);
    insert_sides(world, cfg, body, b.size_m);
    let k = support_body.len();
    Ok(SimBox {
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
    })
}

/// The simulator's own guard on a box (the scenario module validates files with their lines).
fn check_box(bi: usize, b: &BoxSpec) -> Result<(), SimError> {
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
    Ok(())
}

/// The support spheres of a box at the points of its [`SupportKind`], lowest points on its
/// bottom face, in [`SupportKind::points_body`] order (uniform: the `n x n` grid of
/// [`SimConfig::support_grid`], row by row along its length). Returns their body-frame positions
/// and their handles, in the same order.
///
/// Sphere radius: [`SUPPORT_SPHERE_RADIUS_M`], at most half a grid cell for the uniform grid
/// and at most the inset of the other kinds' points from the footprint's edges (5 % of the
/// shorter side), so every sphere stays under the box.
fn insert_supports(
    world: &mut PhysicsWorld,
    cfg: &SimConfig,
    body: RigidBodyHandle,
    b: &BoxSpec,
) -> (Vec<[f64; 2]>, Vec<ColliderHandle>) {
    let n = cfg.support_grid;
    let [l, w, h] = b.size_m;
    let r_s = match b.support {
        SupportKind::Uniform => SUPPORT_SPHERE_RADIUS_M.min(0.5 * l.min(w) / n as f64),
        _ => SUPPORT_SPHERE_RADIUS_M.min(0.5 * (1.0 - SUPPORT_EXTENT) * l.min(w)),
    };
    let support_body = b.support.points_body(l, w, n);
    let mut supports = Vec::with_capacity(support_body.len());
    // With the planar solve rapier's table contacts are frictionless (`Min` with 0).
    let support_friction = match cfg.table_friction {
        TableFriction::Planar => 0.0,
        TableFriction::Rapier => b.friction as f32,
    };
    for &[x, y] in &support_body {
        supports.push(
            world.insert_collider(
                ColliderBuilder::ball(r_s as f32)
                    .translation(Vector::new(x as f32, y as f32, (-0.5 * h + r_s) as f32))
                    .density(0.0)
                    .friction(support_friction)
                    .friction_combine_rule(CoefficientCombineRule::Average)
                    .collision_groups(groups(G_SUPPORT, G_TABLE)),
                Some(body),
            ),
        );
    }
    (support_body, supports)
}

/// A box's two side cuboids, raised by [`SIDE_LIFT_M`]: the one other boxes touch (box-box
/// friction), then the one the pusher touches.
fn insert_sides(
    world: &mut PhysicsWorld,
    cfg: &SimConfig,
    body: RigidBodyHandle,
    [l, w, h]: [f64; 3],
) {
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
}

/// The scenario's hinges, in file order: revolute impulse joints about world z at the anchor, at
/// the height of the lower box's centre; anchors expressed in each box's frame from the start
/// poses.
///
/// # Errors
/// [`SimError::BadHinge`] for a hinge naming a box that does not exist, or one box twice.
pub(super) fn insert_hinges(
    world: &mut PhysicsWorld,
    scenario: &Scenario,
    boxes: &[SimBox],
) -> Result<(), SimError> {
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
    Ok(())
}
