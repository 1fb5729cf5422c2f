//! A box's footprint on the table: where it stands and how large it is.

use serde::{Deserialize, Serialize};

use crate::PlanarPose;

/// A rectangle on the table: a box's footprint (or its top face mapped to a plane), as a pose
/// and its two side lengths. The planner's name for the same two sides is
/// `BoxSize { length_m, width_m }`.
///
/// # Frames
/// `pose` is the rectangle's centre in the world frame (`x_m`, `y_m` in metres, z up) and the
/// heading of its length axis, `theta_rad` about world z: body x runs along `length_m`, body y
/// along `width_m`.
///
/// A rectangle looks the same turned by pi (by pi/2 when it is square), so the type does not
/// wrap the angle: whoever makes a footprint says which representative it holds. Perception's
/// placements from one image give `theta_rad` in `(-pi/2, pi/2]` with `length_m >= width_m`;
/// its tracking continues the angle from frame to frame.
///
/// ```
/// use slp_hal::{BoxFootprint, PlanarPose};
///
/// let a = BoxFootprint::new(PlanarPose::new(0.40, 0.00, 0.3), 0.100, 0.096);
/// let b = BoxFootprint::new(PlanarPose::new(0.43, 0.04, 1.2), 0.120, 0.050);
/// assert!(a.is_square(0.006) && !b.is_square(0.006));
/// assert_eq!(a.symmetry_rad(0.006), std::f64::consts::FRAC_PI_2);
/// assert_eq!(b.symmetry_rad(0.006), std::f64::consts::PI);
/// assert!((a.centre_distance_m(&b) - 0.05).abs() < 1e-12);
/// assert!((a.size_difference_m(&b) - 0.046).abs() < 1e-12);
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct BoxFootprint {
    /// Centre and heading of the length axis, world frame.
    pub pose: PlanarPose,
    /// Side along the heading (body x), metres.
    pub length_m: f64,
    /// Side across the heading (body y), metres.
    pub width_m: f64,
}

impl BoxFootprint {
    /// A footprint from its pose and side lengths (metres); not validated.
    #[must_use]
    pub const fn new(pose: PlanarPose, length_m: f64, width_m: f64) -> Self {
        Self {
            pose,
            length_m,
            width_m,
        }
    }

    /// True when the two sides differ by less than `tolerance_m`.
    #[must_use]
    pub fn is_square(&self, tolerance_m: f64) -> bool {
        (self.length_m - self.width_m).abs() < tolerance_m
    }

    /// The turn that maps the rectangle onto itself, radians: pi/2 for a square (sides within
    /// `square_tolerance_m`, as [`BoxFootprint::is_square`]), else pi.
    #[must_use]
    pub fn symmetry_rad(&self, square_tolerance_m: f64) -> f64 {
        if self.is_square(square_tolerance_m) {
            std::f64::consts::FRAC_PI_2
        } else {
            std::f64::consts::PI
        }
    }

    /// Distance between the two centres, metres.
    #[must_use]
    pub fn centre_distance_m(&self, other: &Self) -> f64 {
        (self.pose.x_m - other.pose.x_m).hypot(self.pose.y_m - other.pose.y_m)
    }

    /// The larger of the length and width differences, metres (side by side, not modulo a
    /// swap of the sides).
    #[must_use]
    pub fn size_difference_m(&self, other: &Self) -> f64 {
        (self.length_m - other.length_m)
            .abs()
            .max((self.width_m - other.width_m).abs())
    }
}
