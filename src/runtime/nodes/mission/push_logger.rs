//! The mission's pushes as a push log records them (`slp_planner::push_log`): the pusher centre's
//! path from forward kinematics of the measured joint states and the force estimated from their
//! efforts, every [`LOG_DT_S`], from the pre-contact point to the end of the push; the box's
//! pose at rest before it and after it as the executor saw them.

use slp_control::dynamics::ForceEstimator;
use slp_control::kinematics::Kinematics;
use slp_hal::{ArmState, PlanarPose};
use slp_planner::ExecutedPush;

use slp_planner::push_log::{LogPose, LogPusher, LogSize, LoggedPush, MAX_SAMPLE_GAP_S};

/// Sample period of a logged path, s.
pub const LOG_DT_S: f64 = 0.01;
/// Slack on the sample period, s (joint-state stamps are whole nanoseconds).
const DT_SLACK_S: f64 = 1e-6;

/// Appends `s` to `series`, with linearly interpolated samples in a gap wider than the format
/// allows (joint states missed on a busy machine).
fn append(series: &mut Vec<[f64; 3]>, s: [f64; 3]) {
    if let Some(&last) = series.last() {
        let gap = s[0] - last[0];
        if gap > MAX_SAMPLE_GAP_S {
            let n = (gap / LOG_DT_S).ceil() as usize;
            for k in 1..n {
                let f = k as f64 / n as f64;
                series.push([
                    last[0] + f * gap,
                    last[1] + f * (s[1] - last[1]),
                    last[2] + f * (s[2] - last[2]),
                ]);
            }
        }
    }
    series.push(s);
}

/// The path and force of one push, on the log's clock (0 at `from_s` of the trajectory).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PathSampler {
    from_s: f64,
    to_s: f64,
    path: Vec<[f64; 3]>,
    force: Vec<[f64; 3]>,
}

impl PathSampler {
    /// Samples between trajectory times `from_s` and `to_s`.
    #[must_use]
    pub fn new(from_s: f64, to_s: f64) -> Self {
        Self {
            from_s,
            to_s,
            ..Self::default()
        }
    }

    /// One joint state at trajectory time `t_s`; `force` is the estimator once its baseline
    /// is calibrated (before that no force is logged).
    pub fn feed(
        &mut self,
        kin: &Kinematics,
        force: Option<&ForceEstimator>,
        t_s: f64,
        state: &ArmState,
    ) {
        if !(t_s >= self.from_s && t_s <= self.to_s) {
            return;
        }
        let t = t_s - self.from_s;
        if self
            .path
            .last()
            .is_some_and(|last| t - last[0] < LOG_DT_S - DT_SLACK_S)
        {
            return;
        }
        let p = kin.pusher_position(&state.q_rad);
        if !(p.x.is_finite() && p.y.is_finite()) {
            return;
        }
        append(&mut self.path, [t, p.x, p.y]);
        if let Some(est) = force {
            let f = est.estimate(state).force_n;
            if f.x.is_finite() && f.y.is_finite() {
                append(&mut self.force, [t, f.x, f.y]);
            }
        }
    }

    /// The samples: path and force.
    #[must_use]
    pub fn into_samples(self) -> (Vec<[f64; 3]>, Vec<[f64; 3]>) {
        (self.path, self.force)
    }
}

/// A push sent and done, waiting for the observation of where the box came to rest.
#[derive(Debug, Clone, PartialEq)]
pub struct PendingPush {
    /// The pushed box.
    pub box_id: usize,
    /// Its footprint in the executor's axes and its measured height, m.
    pub size_m: [f64; 3],
    /// Where the executor saw it before the push.
    pub start: PlanarPose,
    /// The pusher's radius, m.
    pub radius_m: f64,
    /// Path and force.
    pub samples: PathSampler,
}

impl PendingPush {
    /// The log's line, with the box seen at rest at `end` (its heading read in the axes nearest
    /// the start's, as the executor reads an observation: `disambiguate_axes`), or `None` when
    /// the path has fewer than two samples.
    #[must_use]
    pub fn finish(self, end: PlanarPose, source: &str) -> Option<LoggedPush> {
        let (path, force) = self.samples.into_samples();
        if path.len() < 2 {
            return None;
        }
        let size = slp_planner::BoxSize::new(self.size_m[0], self.size_m[1]);
        let end = slp_planner::executor::disambiguate_axes(vec![end], &[self.start], &[size])[0];
        Some(LoggedPush {
            format_version: slp_planner::push_log::PUSH_LOG_FORMAT_VERSION,
            box_id: self.box_id as u64,
            size: LogSize {
                length_m: self.size_m[0],
                breadth_m: self.size_m[1],
                height_m: self.size_m[2],
            },
            start: LogPose::from(self.start),
            end: LogPose::from(end),
            pusher: LogPusher {
                radius_m: self.radius_m,
                path,
            },
            force: (!force.is_empty()).then_some(force),
            source: Some(source.to_string()),
        })
    }
}

/// `lines` with each end read as the executor read it (the heading in the axes nearest its
/// prediction, which tells a near-square box's quarter turns apart where the start cannot),
/// matched in order by box and start pose; a line the executor has no push for is dropped.
#[must_use]
pub fn with_executor_ends(lines: Vec<LoggedPush>, history: &[ExecutedPush]) -> Vec<LoggedPush> {
    let mut rest = history.iter();
    lines
        .into_iter()
        .filter_map(|mut line| {
            let h = rest.by_ref().find(|h| {
                h.box_id as u64 == line.box_id && LogPose::from(h.step.push.start) == line.start
            })?;
            line.end = LogPose::from(*h.after.get(h.box_id)?);
            Some(line)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_gap_of_missed_joint_states_is_filled_within_the_formats_spacing() {
        let mut s = vec![[0.0, 0.0, 0.0]];
        append(&mut s, [0.05, 0.5, -0.5]);
        assert_eq!(s.len(), 6);
        for w in s.windows(2) {
            assert!(w[1][0] - w[0][0] <= MAX_SAMPLE_GAP_S + 1e-12);
        }
        assert!((s[3][1] - 0.3).abs() < 1e-12 && (s[3][2] + 0.3).abs() < 1e-12);
    }

    #[test]
    fn the_end_heading_is_read_within_a_quarter_turn_of_the_start() {
        let p = PendingPush {
            box_id: 2,
            size_m: [0.1, 0.06, 0.05],
            start: PlanarPose::new(0.4, 0.0, 3.1),
            radius_m: 0.01,
            samples: PathSampler {
                from_s: 0.0,
                to_s: 1.0,
                path: vec![[0.0, 0.3, 0.0], [0.01, 0.31, 0.0]],
                force: Vec::new(),
            },
        };
        // Seen wrapped to (-pi, pi]: -3.0 is 3.28 - 2 pi, 0.18 rad past the start.
        let line = p.finish(PlanarPose::new(0.42, 0.0, -3.0), "test").unwrap();
        assert!((line.end.theta_rad - (-3.0 + std::f64::consts::TAU)).abs() < 1e-12);
        assert_eq!(line.force, None);
        assert_eq!(line.box_id, 2);
    }
}
