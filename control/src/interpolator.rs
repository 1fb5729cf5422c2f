//! The Cartesian interpolator: timed waypoints (x, y, z, yaw, t) to a smooth reference for the
//! pusher centre.
//!
//! Each axis is a piecewise cubic Hermite with Fritsch-Carlson (PCHIP) slopes and zero velocity at
//! both ends. That makes the reference C1 (no velocity jump at any waypoint) and shape-preserving:
//! within a segment an axis never leaves the interval spanned by its two waypoints, so a push a few
//! millimetres above the table never dips below its lowest waypoint. Where an axis changes
//! direction at a waypoint (a corner such as "descend, then push"), its velocity there is zero.

use nalgebra::Vector3;
use slp_hal::CartesianWaypoint;

/// Most waypoints a trajectory can hold. Fixed so a trajectory is a plain value that crosses
/// threads and shared memory without allocation.
pub const MAX_WAYPOINTS: usize = 64;

/// Why a list of waypoints is not a trajectory.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum TrajectoryError {
    /// Fewer than two waypoints.
    #[error("a trajectory needs at least 2 waypoints, got {count}")]
    TooShort {
        /// How many were given.
        count: usize,
    },
    /// More than [`MAX_WAYPOINTS`].
    #[error("a trajectory holds at most {max} waypoints, got {count}")]
    TooLong {
        /// How many were given.
        count: usize,
        /// The capacity.
        max: usize,
    },
    /// A waypoint holds NaN or infinity.
    #[error("waypoint {index} is not finite")]
    NotFinite {
        /// Index of the waypoint.
        index: usize,
    },
    /// The first waypoint is not at t = 0.
    #[error("the first waypoint must be at t = 0 s, not {t_s} s")]
    StartTime {
        /// Its time.
        t_s: f64,
    },
    /// Times do not increase strictly.
    #[error("waypoint {index} at {t_s} s is not after the one before it")]
    TimeNotIncreasing {
        /// Index of the waypoint.
        index: usize,
        /// Its time.
        t_s: f64,
    },
}

/// A timed list of Cartesian waypoints with a sequence number. Fixed size: copying it allocates
/// nothing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trajectory {
    /// Sequence number chosen by the sender; echoed in the control status.
    pub seq: u64,
    len: usize,
    waypoints: [CartesianWaypoint; MAX_WAYPOINTS],
}

impl Trajectory {
    /// Builds a trajectory, checking the waypoints.
    ///
    /// # Errors
    /// [`TrajectoryError`] for too few or too many waypoints, non-finite values, a first time
    /// other than 0 or times that do not increase.
    pub fn new(seq: u64, waypoints: &[CartesianWaypoint]) -> Result<Self, TrajectoryError> {
        let count = waypoints.len();
        if count < 2 {
            return Err(TrajectoryError::TooShort { count });
        }
        if count > MAX_WAYPOINTS {
            return Err(TrajectoryError::TooLong {
                count,
                max: MAX_WAYPOINTS,
            });
        }
        for (index, w) in waypoints.iter().enumerate() {
            if !w.is_finite() {
                return Err(TrajectoryError::NotFinite { index });
            }
            if index == 0 && w.t_s != 0.0 {
                return Err(TrajectoryError::StartTime { t_s: w.t_s });
            }
            if index > 0 && w.t_s <= waypoints[index - 1].t_s {
                return Err(TrajectoryError::TimeNotIncreasing { index, t_s: w.t_s });
            }
        }
        let mut arr = [CartesianWaypoint::default(); MAX_WAYPOINTS];
        arr[..count].copy_from_slice(waypoints);
        Ok(Self {
            seq,
            len: count,
            waypoints: arr,
        })
    }

    /// The waypoints.
    #[must_use]
    pub fn waypoints(&self) -> &[CartesianWaypoint] {
        &self.waypoints[..self.len]
    }

    /// Duration in seconds (time of the last waypoint).
    #[must_use]
    pub fn duration_s(&self) -> f64 {
        self.waypoints[self.len - 1].t_s
    }
}

/// The reference at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CartesianReference {
    /// Pusher centre, m.
    pub position_m: Vector3<f64>,
    /// Pusher centre velocity, m/s.
    pub velocity_m_s: Vector3<f64>,
    /// Tool yaw, rad (unwrapped: continuous across +-pi).
    pub yaw_rad: f64,
    /// Tool yaw rate, rad/s.
    pub yaw_rate_rad_s: f64,
}

const AXES: usize = 4;

/// A trajectory prepared for sampling: PCHIP slopes per axis, and a time scale (>= 1) that slows
/// the whole timeline down uniformly.
///
/// # Real-time
/// [`Interpolator::sample`] allocates nothing and runs in O(log n).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Interpolator {
    trajectory: Trajectory,
    /// Values per axis (x, y, z, unwrapped yaw) at each waypoint.
    values: [[f64; AXES]; MAX_WAYPOINTS],
    /// Slopes per axis at each waypoint, per second of nominal time.
    slopes: [[f64; AXES]; MAX_WAYPOINTS],
    time_scale: f64,
}

fn pchip_slope(h0: f64, h1: f64, d0: f64, d1: f64) -> f64 {
    if d0 * d1 <= 0.0 {
        return 0.0;
    }
    // Fritsch-Carlson weighted harmonic mean (Fritsch & Butland form).
    let w1 = 2.0 * h1 + h0;
    let w2 = h1 + 2.0 * h0;
    (w1 + w2) / (w1 / d0 + w2 / d1)
}

impl Interpolator {
    /// Prepares `trajectory` for sampling at its nominal timing.
    #[must_use]
    pub fn new(trajectory: Trajectory) -> Self {
        let n = trajectory.len;
        let w = &trajectory.waypoints;
        let mut values = [[0.0; AXES]; MAX_WAYPOINTS];
        let mut yaw = w[0].yaw_rad;
        for k in 0..n {
            if k > 0 {
                // Unwrap: take the representative nearest the previous yaw.
                let d = w[k].yaw_rad - w[k - 1].yaw_rad;
                yaw +=
                    d - (2.0 * core::f64::consts::PI) * (d / (2.0 * core::f64::consts::PI)).round();
            }
            values[k] = [w[k].x_m, w[k].y_m, w[k].z_m, yaw];
        }
        let mut slopes = [[0.0; AXES]; MAX_WAYPOINTS];
        for k in 1..n.saturating_sub(1) {
            let h0 = w[k].t_s - w[k - 1].t_s;
            let h1 = w[k + 1].t_s - w[k].t_s;
            for a in 0..AXES {
                let d0 = (values[k][a] - values[k - 1][a]) / h0;
                let d1 = (values[k + 1][a] - values[k][a]) / h1;
                slopes[k][a] = pchip_slope(h0, h1, d0, d1);
            }
        }
        Self {
            trajectory,
            values,
            slopes,
            time_scale: 1.0,
        }
    }

    /// The same path on a timeline stretched by `scale` (>= 1; smaller values are taken as 1).
    #[must_use]
    pub fn with_time_scale(mut self, scale: f64) -> Self {
        self.time_scale = if scale.is_finite() {
            scale.max(1.0)
        } else {
            1.0
        };
        self
    }

    /// The time scale in use (1 = nominal).
    #[must_use]
    pub fn time_scale(&self) -> f64 {
        self.time_scale
    }

    /// The trajectory.
    #[must_use]
    pub fn trajectory(&self) -> &Trajectory {
        &self.trajectory
    }

    /// Duration in seconds on the scaled timeline.
    #[must_use]
    pub fn duration_s(&self) -> f64 {
        self.trajectory.duration_s() * self.time_scale
    }

    /// The reference at time `t_s` from the start (scaled timeline). Before the start it is the
    /// first waypoint, after the end the last one, both at rest.
    #[must_use]
    pub fn sample(&self, t_s: f64) -> CartesianReference {
        let w = &self.trajectory.waypoints;
        let n = self.trajectory.len;
        let tau = t_s / self.time_scale;
        let at_rest = |k: usize| {
            let v = self.values[k];
            CartesianReference {
                position_m: Vector3::new(v[0], v[1], v[2]),
                velocity_m_s: Vector3::zeros(),
                yaw_rad: v[3],
                yaw_rate_rad_s: 0.0,
            }
        };
        if tau.is_nan() || tau <= 0.0 {
            return at_rest(0);
        }
        if tau >= w[n - 1].t_s {
            return at_rest(n - 1);
        }
        // Segment k: w[k].t <= tau < w[k+1].t.
        let (mut lo, mut hi) = (0, n - 1);
        while hi - lo > 1 {
            let mid = (lo + hi) / 2;
            if w[mid].t_s <= tau {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let k = lo;
        let h = w[k + 1].t_s - w[k].t_s;
        let s = (tau - w[k].t_s) / h;
        let (s2, s3) = (s * s, s * s * s);
        let h00 = 2.0 * s3 - 3.0 * s2 + 1.0;
        let h10 = s3 - 2.0 * s2 + s;
        let h01 = -2.0 * s3 + 3.0 * s2;
        let h11 = s3 - s2;
        let dh00 = 6.0 * s2 - 6.0 * s;
        let dh10 = 3.0 * s2 - 4.0 * s + 1.0;
        let dh01 = -6.0 * s2 + 6.0 * s;
        let dh11 = 3.0 * s2 - 2.0 * s;
        let mut p = [0.0; AXES];
        let mut v = [0.0; AXES];
        for a in 0..AXES {
            let (y0, y1) = (self.values[k][a], self.values[k + 1][a]);
            let (m0, m1) = (self.slopes[k][a], self.slopes[k + 1][a]);
            p[a] = h00 * y0 + h10 * h * m0 + h01 * y1 + h11 * h * m1;
            // d/dtau, then the time scale: d/dt = (1/scale) d/dtau.
            v[a] = (dh00 * y0 + dh10 * h * m0 + dh01 * y1 + dh11 * h * m1) / h / self.time_scale;
        }
        CartesianReference {
            position_m: Vector3::new(p[0], p[1], p[2]),
            velocity_m_s: Vector3::new(v[0], v[1], v[2]),
            yaw_rad: p[3],
            yaw_rate_rad_s: v[3],
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn wp(x: f64, y: f64, z: f64, yaw: f64, t: f64) -> CartesianWaypoint {
        CartesianWaypoint {
            x_m: x,
            y_m: y,
            z_m: z,
            yaw_rad: yaw,
            t_s: t,
        }
    }

    fn push_path() -> Trajectory {
        Trajectory::new(
            1,
            &[
                wp(0.30, 0.0, 0.30, 0.0, 0.0),
                wp(0.40, 0.05, 0.15, 0.3, 1.0),
                wp(0.40, 0.05, 0.02, 0.3, 1.8),
                wp(0.48, 0.05, 0.02, 0.3, 3.0),
                wp(0.47, 0.06, 0.20, -3.0, 4.0),
            ],
        )
        .unwrap()
    }

    #[test]
    fn passes_through_every_waypoint_and_rests_at_the_ends() {
        let it = Interpolator::new(push_path());
        for w in it.trajectory().waypoints() {
            let r = it.sample(w.t_s);
            assert!(
                (r.position_m - w.position()).norm() < 1e-12,
                "at t={}",
                w.t_s
            );
        }
        assert_eq!(it.sample(0.0).velocity_m_s, Vector3::zeros());
        assert_eq!(it.sample(4.0).velocity_m_s, Vector3::zeros());
        assert_eq!(it.sample(-1.0).position_m, it.sample(0.0).position_m);
        assert_eq!(it.sample(9.0).position_m, it.sample(4.0).position_m);
    }

    #[test]
    fn velocity_is_continuous_across_waypoints() {
        let it = Interpolator::new(push_path());
        let eps = 1e-7;
        for w in &it.trajectory().waypoints()[1..4] {
            let before = it.sample(w.t_s - eps);
            let after = it.sample(w.t_s + eps);
            assert!(
                (before.velocity_m_s - after.velocity_m_s).norm() < 1e-5,
                "velocity jump at t={}: {:?} vs {:?}",
                w.t_s,
                before.velocity_m_s,
                after.velocity_m_s
            );
        }
    }

    #[test]
    fn velocity_is_the_derivative_of_position() {
        let it = Interpolator::new(push_path()).with_time_scale(1.7);
        let dt = 1e-6;
        let mut t = 0.01;
        while t < it.duration_s() {
            let fd = (it.sample(t + dt).position_m - it.sample(t - dt).position_m) / (2.0 * dt);
            assert!((fd - it.sample(t).velocity_m_s).norm() < 1e-6, "at t={t}");
            let yaw_fd = (it.sample(t + dt).yaw_rad - it.sample(t - dt).yaw_rad) / (2.0 * dt);
            assert!(
                (yaw_fd - it.sample(t).yaw_rate_rad_s).abs() < 1e-5,
                "at t={t}"
            );
            t += 0.013;
        }
    }

    #[test]
    fn no_overshoot_below_the_lowest_waypoint() {
        let it = Interpolator::new(push_path());
        let mut t = 0.0;
        while t <= 4.0 {
            assert!(
                it.sample(t).position_m.z >= 0.02 - 1e-12,
                "z below push height at t={t}"
            );
            t += 0.001;
        }
    }

    #[test]
    fn yaw_is_unwrapped_across_pi() {
        // 0.3 rad then -3.0 rad: the short way round is +2.98 rad, to 3.283 unwrapped.
        let it = Interpolator::new(push_path());
        let end = it.sample(4.0).yaw_rad;
        assert!(
            (end - (2.0 * core::f64::consts::PI - 3.0)).abs() < 1e-12,
            "{end}"
        );
    }

    #[test]
    fn time_scale_slows_the_timeline_uniformly() {
        let base = Interpolator::new(push_path());
        let slow = base.with_time_scale(2.0);
        assert_eq!(slow.duration_s(), 8.0);
        let a = base.sample(1.3);
        let b = slow.sample(2.6);
        assert!((a.position_m - b.position_m).norm() < 1e-12);
        assert!((a.velocity_m_s / 2.0 - b.velocity_m_s).norm() < 1e-12);
        assert_eq!(base.with_time_scale(0.2).time_scale(), 1.0);
    }

    #[test]
    fn bad_waypoints_are_rejected_with_the_reason() {
        let a = wp(0.0, 0.0, 0.1, 0.0, 0.0);
        assert_eq!(
            Trajectory::new(0, &[a]).unwrap_err(),
            TrajectoryError::TooShort { count: 1 }
        );
        let mut b = a;
        b.t_s = 0.0;
        assert_eq!(
            Trajectory::new(0, &[a, b]).unwrap_err(),
            TrajectoryError::TimeNotIncreasing { index: 1, t_s: 0.0 }
        );
        b.t_s = 1.0;
        b.z_m = f64::NAN;
        assert_eq!(
            Trajectory::new(0, &[a, b]).unwrap_err(),
            TrajectoryError::NotFinite { index: 1 }
        );
        let mut c = a;
        c.t_s = 0.5;
        assert_eq!(
            Trajectory::new(0, &[c, b]).unwrap_err(),
            TrajectoryError::StartTime { t_s: 0.5 }
        );
        let many: Vec<_> = (0..65)
            .map(|i| wp(0.0, 0.0, 0.1, 0.0, f64::from(i)))
            .collect();
        assert_eq!(
            Trajectory::new(0, &many).unwrap_err(),
            TrajectoryError::TooLong {
                count: 65,
                max: MAX_WAYPOINTS
            }
        );
    }
}
