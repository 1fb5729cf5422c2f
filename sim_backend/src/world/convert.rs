//! From slp's nalgebra `f64` types to rapier's single-precision glam types, for building the
//! world (the rest of the module widens rapier's `f32` values with `f64::from` where it reads them).

use nalgebra::{Isometry3, Matrix3, UnitQuaternion, Vector3};
use rapier3d::math::{Pose, Rotation, Vector};

/// A vector, narrowed to `f32`.
pub(super) fn v3(v: &Vector3<f64>) -> Vector {
    Vector::new(v.x as f32, v.y as f32, v.z as f32)
}

/// A rotation, narrowed to `f32` and renormalised.
pub(super) fn rot(q: &UnitQuaternion<f64>) -> Rotation {
    Rotation::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32).normalize()
}

/// A rigid transform, narrowed to `f32`.
pub(super) fn pose(t: &Isometry3<f64>) -> Pose {
    Pose::from_parts(v3(&t.translation.vector), rot(&t.rotation))
}

/// A 3 x 3 matrix, narrowed to `f32`.
pub(super) fn mat3(m: &Matrix3<f64>) -> rapier3d::math::Matrix {
    rapier3d::math::Matrix::from_cols(
        Vector::new(m[(0, 0)] as f32, m[(1, 0)] as f32, m[(2, 0)] as f32),
        Vector::new(m[(0, 1)] as f32, m[(1, 1)] as f32, m[(2, 1)] as f32),
        Vector::new(m[(0, 2)] as f32, m[(1, 2)] as f32, m[(2, 2)] as f32),
    )
}
