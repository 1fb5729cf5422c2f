//! What the LWA3 driver's test files share.

use slp_hal::{JointLimits, JointVec};

/// The spec's LWA3 limits (the URDF's; slp-hal cannot load the URDF itself).
// 3.1415 is the spec's number, not an approximation of pi.
#[allow(clippy::approx_constant)]
pub fn limits() -> JointLimits {
    let p = [3.1415, 1.97, 3.1415, 1.97, 3.1415, 1.97, 3.1415];
    JointLimits {
        pos_min_rad: -JointVec::from_column_slice(&p),
        pos_max_rad: JointVec::from_column_slice(&p),
        vel_max_rad_s: JointVec::repeat(2.0),
        effort_max_nm: JointVec::from_column_slice(&[370.0, 370.0, 176.0, 176.0, 41.6, 20.1, 9.6]),
    }
}
