//! Forward kinematics and the geometric Jacobian of the 7-joint arm, at the pusher centre.
//!
//! Everything is precomputed from a [`RobotModel`] in [`Kinematics::new`]: the joint origins, axes,
//! the flange-to-pusher transform and the stem. No number of the arm is written here; the URDF is
//! the one source.
//!
//! # Frames
//! World = the robot base frame (the URDF root link), z up. Link `i` (0-based here, joint `i + 1`
//! of the URDF) is the joint frame rotated by `q[i]` about the joint axis. The tool (pusher) frame
//! has its origin at the sphere centre and its z axis along the flange normal, pointing from the
//! flange to the sphere.

use nalgebra::{Isometry3, Point3, SMatrix, Unit, UnitQuaternion, Vector3};
use slp_hal::{JointLimits, JointVec, N_JOINTS};

use crate::model::RobotModel;

/// A 6 x 7 matrix: the geometric Jacobian, rows `[linear; angular]` (nalgebra has no alias for it).
pub type Matrix6x7<T> = SMatrix<T, 6, N_JOINTS>;
/// A 3 x 7 matrix: the position Jacobian.
pub type Matrix3x7<T> = SMatrix<T, 3, N_JOINTS>;

/// Every link frame and the pusher frame for one joint position.
///
/// # Frames
/// `t_world_link[i]` is link `i + 1` of the URDF (the child of joint `i + 1`): joint `i + 1`'s
/// frame rotated by `q[i]`. `t_world_pusher` has its origin at the sphere centre.
#[derive(Clone, Copy, Debug)]
pub struct ChainFrames {
    /// Link frames, base to tip.
    pub t_world_link: [Isometry3<f64>; N_JOINTS],
    /// The pusher (tool) frame: origin at the sphere centre, z along the flange normal.
    pub t_world_pusher: Isometry3<f64>,
}

impl Default for ChainFrames {
    fn default() -> Self {
        Self {
            t_world_link: [Isometry3::identity(); N_JOINTS],
            t_world_pusher: Isometry3::identity(),
        }
    }
}

/// What one forward pass yields, in the form the Jacobian and the IK objectives want: world joint
/// axes and origins, and the tool frame. Plain vectors so that the hot loops do no quaternion work.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Chain {
    /// World joint axes (unit).
    pub axis: [Vector3<f64>; N_JOINTS],
    /// World joint origins (= link frame origins).
    pub origin: [Vector3<f64>; N_JOINTS],
    /// Pusher centre, world.
    pub pusher: Vector3<f64>,
    /// Tool x axis, world.
    pub tool_x: Vector3<f64>,
    /// Tool z axis, world (flange to sphere).
    pub tool_z: Vector3<f64>,
    /// The stem's two ends, world (equal to the pusher centre when the model has no stem).
    pub stem_ends: [Vector3<f64>; 2],
}

/// Forward kinematics and Jacobians of the arm, precomputed from a [`RobotModel`].
///
/// # Real-time
/// Every method after [`Kinematics::new`] works on fixed-size stack values: no heap, no locks, no
/// panics. Results are bit-for-bit deterministic for the same inputs.
#[derive(Clone, Debug)]
pub struct Kinematics {
    t_parent_joint: [Isometry3<f64>; N_JOINTS],
    axis_local: [Unit<Vector3<f64>>; N_JOINTS],
    t_flange_pusher: Isometry3<f64>,
    pusher_radius_m: f64,
    /// The stem's ends in the pusher frame, when there is a stem.
    stem_ends_pusher: Option<[Point3<f64>; 2]>,
    limits: JointLimits,
    /// Joint 1's origin: fixed in the world whatever q is.
    base_origin: Vector3<f64>,
    /// An upper bound on the pusher's distance from `base_origin`: the sum of the segment
    /// lengths between successive joint origins and the pusher.
    reach_bound_m: f64,
}

impl Kinematics {
    /// Precomputes the chain from the model.
    ///
    /// # Real-time
    /// Not for the control loop (it copies the model's numbers once); everything else is.
    #[must_use]
    pub fn new(model: &RobotModel) -> Self {
        let t_parent_joint = core::array::from_fn(|i| model.joints[i].t_parent_joint);
        let axis_local = core::array::from_fn(|i| model.joints[i].axis);
        let stem_ends_pusher = model.pusher.stem.map(|s| {
            let h = 0.5 * s.length_m;
            [
                s.t_pusher_stem * Point3::new(0.0, 0.0, -h),
                s.t_pusher_stem * Point3::new(0.0, 0.0, h),
            ]
        });
        let base_origin = t_parent_joint[0].translation.vector;
        // Segment lengths do not depend on q (joint rotations happen at the origins), so the
        // zero pose gives them all.
        let mut t = Isometry3::identity();
        let mut prev = base_origin;
        let mut reach = 0.0;
        for tj in &t_parent_joint {
            t *= tj;
            reach += (t.translation.vector - prev).norm();
            prev = t.translation.vector;
        }
        reach += model.pusher.t_flange_pusher.translation.vector.norm();
        Self {
            t_parent_joint,
            axis_local,
            t_flange_pusher: model.pusher.t_flange_pusher,
            pusher_radius_m: model.pusher.radius_m,
            stem_ends_pusher,
            limits: model.limits,
            base_origin,
            reach_bound_m: reach,
        }
    }

    /// The pusher sphere's radius, m.
    #[must_use]
    pub fn pusher_radius_m(&self) -> f64 {
        self.pusher_radius_m
    }

    /// The joint limits of the model.
    #[must_use]
    pub fn limits(&self) -> &JointLimits {
        &self.limits
    }

    /// Joint 1's origin in the world: the one chain point that never moves.
    #[must_use]
    pub fn base_origin_m(&self) -> Vector3<f64> {
        self.base_origin
    }

    /// An upper bound on the pusher centre's distance from [`Self::base_origin_m`], m.
    #[must_use]
    pub fn reach_bound_m(&self) -> f64 {
        self.reach_bound_m
    }

    /// Every link frame and the pusher frame at `q`.
    ///
    /// # Real-time
    /// Allocation-free; seven quaternion products and seven `sin_cos`.
    pub fn forward(&self, q: &JointVec, frames: &mut ChainFrames) {
        let mut t = Isometry3::identity();
        for i in 0..N_JOINTS {
            t = t
                * self.t_parent_joint[i]
                * UnitQuaternion::from_axis_angle(&self.axis_local[i], q[i]);
            frames.t_world_link[i] = t;
        }
        frames.t_world_pusher = t * self.t_flange_pusher;
    }

    /// The chain in vector form (see [`Chain`]).
    pub(crate) fn chain(&self, q: &JointVec) -> Chain {
        let mut t = Isometry3::identity();
        let mut axis = [Vector3::zeros(); N_JOINTS];
        let mut origin = [Vector3::zeros(); N_JOINTS];
        for i in 0..N_JOINTS {
            t = t
                * self.t_parent_joint[i]
                * UnitQuaternion::from_axis_angle(&self.axis_local[i], q[i]);
            // The axis is fixed in the rotating frame, so the link frame maps it like the joint
            // frame does.
            axis[i] = t.rotation * self.axis_local[i].into_inner();
            origin[i] = t.translation.vector;
        }
        let tp = t * self.t_flange_pusher;
        let pusher = tp.translation.vector;
        let stem_ends = match &self.stem_ends_pusher {
            Some([a, b]) => [(tp * a).coords, (tp * b).coords],
            None => [pusher, pusher],
        };
        Chain {
            axis,
            origin,
            pusher,
            tool_x: tp.rotation * Vector3::x(),
            tool_z: tp.rotation * Vector3::z(),
            stem_ends,
        }
    }

    /// The pusher frame `t_world_pusher` at `q` (origin at the sphere centre).
    ///
    /// # Real-time
    /// Allocation-free.
    #[must_use]
    pub fn pusher_pose(&self, q: &JointVec) -> Isometry3<f64> {
        let mut t = Isometry3::identity();
        for i in 0..N_JOINTS {
            t = t
                * self.t_parent_joint[i]
                * UnitQuaternion::from_axis_angle(&self.axis_local[i], q[i]);
        }
        t * self.t_flange_pusher
    }

    /// The pusher (sphere) centre at `q`, world frame, m.
    ///
    /// # Real-time
    /// Allocation-free.
    #[must_use]
    pub fn pusher_position(&self, q: &JointVec) -> Vector3<f64> {
        self.pusher_pose(q).translation.vector
    }

    /// The geometric Jacobian at the pusher centre: rows 0..3 the linear velocity of the sphere
    /// centre, rows 3..6 the angular velocity, both in world axes, per unit joint velocity.
    ///
    /// # Real-time
    /// Allocation-free.
    #[must_use]
    pub fn jacobian(&self, q: &JointVec) -> Matrix6x7<f64> {
        let c = self.chain(q);
        let mut j = Matrix6x7::zeros();
        for i in 0..N_JOINTS {
            let lin = c.axis[i].cross(&(c.pusher - c.origin[i]));
            j.fixed_view_mut::<3, 1>(0, i).copy_from(&lin);
            j.fixed_view_mut::<3, 1>(3, i).copy_from(&c.axis[i]);
        }
        j
    }

    /// The linear rows of [`Self::jacobian`]: the pusher centre's velocity per joint velocity.
    ///
    /// # Real-time
    /// Allocation-free.
    #[must_use]
    pub fn position_jacobian(&self, q: &JointVec) -> Matrix3x7<f64> {
        let c = self.chain(q);
        Self::position_jacobian_of(&c)
    }

    pub(crate) fn position_jacobian_of(c: &Chain) -> Matrix3x7<f64> {
        let mut j = Matrix3x7::zeros();
        for i in 0..N_JOINTS {
            j.set_column(i, &c.axis[i].cross(&(c.pusher - c.origin[i])));
        }
        j
    }

    /// The angle between the tool z axis (flange to sphere) and world -z, radians in `[0, pi]`:
    /// 0 when the pusher points straight down.
    ///
    /// # Real-time
    /// Allocation-free.
    #[must_use]
    pub fn tool_tilt_rad(&self, q: &JointVec) -> f64 {
        tilt_of(&(self.pusher_pose(q).rotation * Vector3::z()))
    }

    /// The heading of the tool x axis projected on the table, radians in `(-pi, pi]` about world
    /// z from world x. Ill-defined (but finite) when the tool x axis is vertical.
    ///
    /// # Real-time
    /// Allocation-free.
    #[must_use]
    pub fn tool_yaw_rad(&self, q: &JointVec) -> f64 {
        let x = self.pusher_pose(q).rotation * Vector3::x();
        x.y.atan2(x.x)
    }

    /// The lowest world z, m, over every joint origin from joint 2 on, the flange and both ends of
    /// the pusher stem: the arm's "every link above the table" check. The sphere itself is not
    /// included (the caller checks it against the table plus the radius).
    ///
    /// # Real-time
    /// Allocation-free.
    #[must_use]
    pub fn lowest_point_m(&self, q: &JointVec) -> f64 {
        lowest_of(&self.chain(q))
    }
}

/// The tilt of a tool z axis from world -z.
pub(crate) fn tilt_of(z: &Vector3<f64>) -> f64 {
    (-z.z).clamp(-1.0, 1.0).acos()
}

/// The lowest point of a chain (see [`Kinematics::lowest_point_m`]). Joint 1's origin (index 0)
/// is fixed, so the scan starts at joint 2; the flange is joint 7's origin (index 6).
pub(crate) fn lowest_of(c: &Chain) -> f64 {
    let mut z = f64::INFINITY;
    for o in &c.origin[1..] {
        z = z.min(o.z);
    }
    z.min(c.stem_ends[0].z).min(c.stem_ends[1].z)
}
