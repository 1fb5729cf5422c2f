//! Where the arm holds the pusher's marker while the camera is calibrated: the same points for
//! `slp perceive`, the mission and the tests that render the marker.

use slp_sim::scenario::LabScenario;

/// Lowest height of the calibration plane (the pusher centre), m: above every built-in box plus
/// the pusher's radius, so straight moves between points clear them.
pub const CAL_PLANE_Z_M: f64 = 0.08;
/// Room kept between the pusher's bottom and the top of the tallest box, m.
pub const CAL_CLEARANCE_M: f64 = 0.015;

/// The calibration plane of a table: [`CAL_PLANE_Z_M`], or higher where the scenario's tallest
/// box and the pusher's radius need it (with [`CAL_CLEARANCE_M`]), so that the sweep between the
/// points passes over every box instead of through it.
#[must_use]
pub fn calibration_plane_z_m(scenario: &LabScenario) -> f64 {
    let tallest = scenario.heights_m().fold(0.0_f64, f64::max);
    let needed = tallest + scenario.pusher.radius_m + CAL_CLEARANCE_M;
    // Within a micrometre of the lowest plane is the lowest plane (5 + 1.5 + 1.5 cm is not
    // exactly 8 cm in binary).
    if needed <= CAL_PLANE_Z_M + 1e-6 {
        CAL_PLANE_Z_M
    } else {
        needed
    }
}

/// Calibration points: a 3 x 3 grid on the calibration plane at `plane_z_m`, the same grid's
/// corners higher up (non-coplanar points for the projective camera), and held-out points
/// between them; world, metres, (fit, held out). `slp perceive` and the mission move the pusher
/// to these (on [`calibration_plane_z_m`]); the integration tests render the marker at them.
#[must_use]
pub fn calibration_targets(plane_z_m: f64) -> (Vec<[f64; 3]>, Vec<[f64; 3]>) {
    let z = plane_z_m;
    let mut fit = Vec::new();
    for &x in &[0.32, 0.45, 0.58] {
        for &y in &[-0.22, 0.0, 0.22] {
            fit.push([x, y, z]);
        }
    }
    for &(x, y) in &[(0.34, -0.18), (0.56, 0.18), (0.56, -0.18), (0.34, 0.18)] {
        fit.push([x, y, z + 0.10]);
    }
    fit.push([0.45, 0.0, z + 0.20]);
    fit.push([0.40, 0.10, z + 0.16]);
    let held = vec![
        [0.385, 0.11, z],
        [0.515, -0.11, z],
        [0.385, -0.11, z],
        [0.515, 0.11, z],
        [0.45, -0.05, z + 0.12],
    ];
    (fit, held)
}
