//! Where the arm holds the pusher's marker while the camera is calibrated: the same points for
//! `slp perceive`, the mission and the tests that render the marker.

/// Height of the calibration plane (the pusher centre): above every built-in box plus the
/// pusher's radius, so straight moves between points clear them.
pub const CAL_PLANE_Z_M: f64 = 0.08;

/// Calibration points: a 3 x 3 grid on the calibration plane, the same grid's corners higher up
/// (non-coplanar points for the projective camera), and held-out points between them; world,
/// metres, (fit, held out). `slp perceive` and the mission move the pusher to these; the
/// integration tests render the marker at them.
#[must_use]
pub fn calibration_targets() -> (Vec<[f64; 3]>, Vec<[f64; 3]>) {
    let z = CAL_PLANE_Z_M;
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
