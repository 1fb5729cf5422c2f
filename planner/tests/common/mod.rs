//! The fixture the planner's tests and benches share: the built-in `three-boxes` scenario
//! (assets/scenarios/three-boxes.toml) as a planning problem.

use slp_hal::PlanarPose;
use slp_planner::{BoxSize, Problem, Table, Tolerance};

/// The table of `three-boxes`.
pub const TABLE: Table = Table {
    center_m: [0.45, 0.0],
    size_m: [0.5, 0.7],
};

/// The scenario `three-boxes` as a planning problem.
pub fn three_boxes() -> Problem {
    Problem {
        sizes: vec![
            BoxSize::new(0.10, 0.06),
            BoxSize::new(0.08, 0.08),
            BoxSize::new(0.12, 0.05),
        ],
        start: vec![
            PlanarPose::new(0.38, -0.15, 0.30),
            PlanarPose::new(0.55, -0.02, 0.0),
            PlanarPose::new(0.48, 0.22, 0.60),
        ],
        goal: vec![
            PlanarPose::new(0.50, 0.10, -0.40),
            PlanarPose::new(0.40, 0.24, 0.0),
            PlanarPose::new(0.40, -0.16, 1.00),
        ],
        table: TABLE,
        tolerance: Tolerance {
            position_m: 0.01,
            angle_rad: 0.087,
        },
        pusher_radius_m: 0.015,
    }
}
