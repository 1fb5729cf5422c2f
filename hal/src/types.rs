//! The vocabulary: fixed-size joint vectors, poses and timestamps.

use nalgebra::{Isometry3, SVector, Vector3};
use serde::{Deserialize, Serialize};

use crate::{Arm, Camera, Clock};

/// Number of joints of the Schunk LWA3 (and of every arm this stack drives).
pub const N_JOINTS: usize = 7;

/// One value per joint, in joint order from the base. Fixed size: never allocates.
pub type JointVec = SVector<f64, N_JOINTS>;

/// A point or direction in metres, world frame unless the name says otherwise.
pub type Vec3 = Vector3<f64>;

/// A rigid transform, read right to left: `t_world_tool * p_tool` is a world point.
pub type SpatialPose = Isometry3<f64>;

/// A time stamp or duration in nanoseconds, on the clock named by the context (the injected
/// [`Clock`]: simulated time in lockstep, `CLOCK_MONOTONIC` otherwise).
pub type TimestampNs = u64;

/// A planar pose on the table: `x_m`, `y_m` in metres and `theta_rad` about world z.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct PlanarPose {
    /// x in metres, world frame.
    pub x_m: f64,
    /// y in metres, world frame.
    pub y_m: f64,
    /// Heading about world z in radians.
    pub theta_rad: f64,
}

impl PlanarPose {
    /// A pose from x, y (metres) and theta (radians).
    #[must_use]
    pub const fn new(x_m: f64, y_m: f64, theta_rad: f64) -> Self {
        Self {
            x_m,
            y_m,
            theta_rad,
        }
    }

    /// True when every component is finite.
    #[must_use]
    pub fn is_finite(&self) -> bool {
        self.x_m.is_finite() && self.y_m.is_finite() && self.theta_rad.is_finite()
    }

    /// Maps a point given in this pose's body axes to the world frame.
    #[must_use]
    pub fn transform_point(&self, p_body: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.theta_rad.sin_cos();
        [
            self.x_m + c * p_body[0] - s * p_body[1],
            self.y_m + s * p_body[0] + c * p_body[1],
        ]
    }

    /// Maps a world point into this pose's body axes.
    #[must_use]
    pub fn inverse_transform_point(&self, p_world: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.theta_rad.sin_cos();
        let dx = p_world[0] - self.x_m;
        let dy = p_world[1] - self.y_m;
        [c * dx + s * dy, -s * dx + c * dy]
    }
}

/// A timed Cartesian waypoint for the pusher centre: position in metres (world frame), tool yaw
/// in radians about world z, and the time from the start of its trajectory in seconds.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct CartesianWaypoint {
    /// Pusher centre x, metres.
    pub x_m: f64,
    /// Pusher centre y, metres.
    pub y_m: f64,
    /// Pusher centre z, metres above the table top.
    pub z_m: f64,
    /// Tool yaw about world z, radians.
    pub yaw_rad: f64,
    /// Time from the trajectory's start, seconds.
    pub t_s: f64,
}

impl CartesianWaypoint {
    /// The waypoint's position.
    #[must_use]
    pub fn position(&self) -> Vec3 {
        Vec3::new(self.x_m, self.y_m, self.z_m)
    }

    /// True when every component is finite.
    #[must_use]
    pub fn is_finite(&self) -> bool {
        self.x_m.is_finite()
            && self.y_m.is_finite()
            && self.z_m.is_finite()
            && self.yaw_rad.is_finite()
            && self.t_s.is_finite()
    }
}

/// A backend bundle: the arm, the optional camera and the clock of one backend (the simulator, or
/// the LWA3 with a lab camera), handed to the application as one value.
pub struct Backend<A: Arm, C: Camera, K: Clock> {
    /// The arm.
    pub arm: A,
    /// The overhead camera, when the backend has one.
    pub camera: Option<C>,
    /// The clock every timestamp of this backend comes from.
    pub clock: K,
}
