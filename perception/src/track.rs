//! Tracking boxes between frames (paper section II.C): the assignment of this frame's boxes to
//! the previous ones that minimises the summed distance, solved by the Hungarian algorithm in
//! O(N^3) (the paper enumerates permutations); orientation continuity modulo the rectangle's
//! symmetry (pi, or pi/2 for a square); boxes that vanish (kept for a while, so one that leaves
//! the view and comes back gets its id again when its size matches) and boxes that appear.
//!
//! Mismatched counts follow the paper: what can be matched is matched and the farthest are left
//! out ("ignore the object that is farthest away"), and every such case is reported as an event.
//!
//! An observation is a [`BoxFootprint`] in the world, `theta_rad` any representative.

use serde::Serialize;
use slp_hal::BoxFootprint;

/// The optimal assignment for a `rows x cols` cost matrix (row major) with `rows <= cols`
/// (transpose otherwise): `out[r]` is the column of row `r`, minimising the summed cost.
/// Non-finite costs are treated as very large. O(rows^2 cols).
///
/// ```
/// use slp_perception::track::hungarian;
/// let cost = [4.0, 1.0, 3.0, 2.0, 0.0, 5.0, 3.0, 2.0, 2.0];
/// assert_eq!(hungarian(&cost, 3, 3), vec![1, 0, 2]);
/// ```
#[must_use]
pub fn hungarian(cost: &[f64], rows: usize, cols: usize) -> Vec<usize> {
    if rows == 0 || cols == 0 || cost.len() != rows * cols {
        return Vec::new();
    }
    if rows > cols {
        let t: Vec<f64> = (0..cols * rows)
            .map(|k| cost[(k % rows) * cols + k / rows])
            .collect();
        let col_of = hungarian(&t, cols, rows);
        // col_of[c] = row for column c; invert (rows without a column get usize::MAX).
        let mut out = vec![usize::MAX; rows];
        for (c, &r) in col_of.iter().enumerate() {
            if r < rows {
                out[r] = c;
            }
        }
        return out;
    }
    let big = cost
        .iter()
        .filter(|c| c.is_finite())
        .fold(0.0f64, |m, c| m.max(c.abs()))
        * 4.0
        * (rows as f64 + 1.0)
        + 1.0;
    let a = |r: usize, c: usize| {
        let v = cost[r * cols + c];
        if v.is_finite() { v } else { big }
    };
    // Potentials u (rows), v (cols); p[c] = row matched to column c (1-based, 0 = none).
    let n = rows;
    let m = cols;
    let mut u = vec![0.0; n + 1];
    let mut v = vec![0.0; m + 1];
    let mut p = vec![0usize; m + 1];
    let mut way = vec![0usize; m + 1];
    for i in 1..=n {
        p[0] = i;
        let mut j0 = 0;
        let mut minv = vec![f64::INFINITY; m + 1];
        let mut used = vec![false; m + 1];
        loop {
            used[j0] = true;
            let i0 = p[j0];
            let mut delta = f64::INFINITY;
            let mut j1 = 0;
            for j in 1..=m {
                if !used[j] {
                    let cur = a(i0 - 1, j - 1) - u[i0] - v[j];
                    if cur < minv[j] {
                        minv[j] = cur;
                        way[j] = j0;
                    }
                    if minv[j] < delta {
                        delta = minv[j];
                        j1 = j;
                    }
                }
            }
            for j in 0..=m {
                if used[j] {
                    u[p[j]] += delta;
                    v[j] -= delta;
                } else {
                    minv[j] -= delta;
                }
            }
            j0 = j1;
            if p[j0] == 0 {
                break;
            }
        }
        loop {
            let j1 = way[j0];
            p[j0] = p[j1];
            j0 = j1;
            if j0 == 0 {
                break;
            }
        }
    }
    let mut out = vec![usize::MAX; n];
    for j in 1..=m {
        if p[j] > 0 {
            out[p[j] - 1] = j - 1;
        }
    }
    out
}

/// A tracked box.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Track {
    /// Stable id.
    pub id: usize,
    /// Latest observation, with `theta_rad` continued from the previous one.
    pub footprint: BoxFootprint,
    /// Frames since it was last seen (0 = seen in the latest frame).
    pub missed: u32,
}

/// Tracker settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackerConfig {
    /// A match farther than this is refused (vanish + appear instead), metres. Default 0.08.
    pub max_match_distance_m: f64,
    /// Length and width closer than this make a square (symmetry pi/2), metres. Default 0.006.
    pub square_tolerance_m: f64,
    /// A vanished box is remembered this many frames for re-entry. Default 1000.
    pub max_missed: u32,
    /// A new box takes a remembered id when its length and width are each within this, metres.
    /// Default 0.006.
    pub reentry_size_tolerance_m: f64,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        Self {
            max_match_distance_m: 0.08,
            square_tolerance_m: 0.006,
            max_missed: 1000,
            reentry_size_tolerance_m: 0.006,
        }
    }
}

/// What happened to a box in one update.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "event", rename_all = "snake_case")]
#[non_exhaustive]
pub enum TrackEvent {
    /// Observation `obs` continued track `id`.
    Matched {
        /// Track id.
        id: usize,
        /// Index in the update's observations.
        obs: usize,
        /// Distance moved, metres.
        distance_m: f64,
    },
    /// A new track for observation `obs`.
    Appeared {
        /// New id.
        id: usize,
        /// Index in the update's observations.
        obs: usize,
    },
    /// A remembered track was seen again (size match).
    Reentered {
        /// Track id.
        id: usize,
        /// Index in the update's observations.
        obs: usize,
    },
    /// Track `id` was not seen (fewer observations than tracks, or too far to match: the paper's
    /// rule leaves the farthest unmatched).
    Vanished {
        /// Track id.
        id: usize,
    },
    /// A match was refused because it was farther than the gate.
    RefusedFar {
        /// Track id.
        id: usize,
        /// Index in the update's observations.
        obs: usize,
        /// Distance, metres.
        distance_m: f64,
    },
}

/// The tracker state.
#[derive(Debug, Clone, Default)]
pub struct Tracker {
    cfg: TrackerConfig,
    tracks: Vec<Track>,
    next_id: usize,
}

/// The representative of `theta` nearest `prev` modulo `period`.
#[must_use]
pub fn continue_angle(theta: f64, prev: f64, period: f64) -> f64 {
    theta + period * ((prev - theta) / period).round()
}

impl Tracker {
    /// An empty tracker.
    #[must_use]
    pub fn new(cfg: TrackerConfig) -> Self {
        Self {
            cfg,
            tracks: Vec::new(),
            next_id: 0,
        }
    }

    /// Every track, seen or remembered, by id.
    #[must_use]
    pub fn tracks(&self) -> &[Track] {
        &self.tracks
    }

    /// Ids of this frame's observations (in their order) after the update, with the events.
    pub fn update(&mut self, obs: &[BoxFootprint]) -> (Vec<usize>, Vec<TrackEvent>) {
        let mut events = Vec::new();
        let mut ids = vec![usize::MAX; obs.len()];
        let active: Vec<usize> = (0..self.tracks.len())
            .filter(|&i| self.tracks[i].missed == 0)
            .collect();
        let dist = |t: &Track, o: &BoxFootprint| t.footprint.centre_distance_m(o);
        // Optimal assignment of observations to the tracks seen last frame.
        let mut matched_track = vec![false; self.tracks.len()];
        if !active.is_empty() && !obs.is_empty() {
            let cost: Vec<f64> = obs
                .iter()
                .flat_map(|o| active.iter().map(move |&t| (t, o)))
                .map(|(t, o)| dist(&self.tracks[t], o))
                .collect();
            let asg = hungarian(&cost, obs.len(), active.len());
            for (oi, &col) in asg.iter().enumerate() {
                if col == usize::MAX {
                    continue;
                }
                let ti = active[col];
                let d = dist(&self.tracks[ti], &obs[oi]);
                if d > self.cfg.max_match_distance_m {
                    events.push(TrackEvent::RefusedFar {
                        id: self.tracks[ti].id,
                        obs: oi,
                        distance_m: d,
                    });
                    continue;
                }
                self.apply(ti, &obs[oi]);
                matched_track[ti] = true;
                ids[oi] = self.tracks[ti].id;
                events.push(TrackEvent::Matched {
                    id: ids[oi],
                    obs: oi,
                    distance_m: d,
                });
            }
        }
        // Remembered tracks (and those just lost) may take the unmatched observations by size.
        let spare: Vec<usize> = (0..obs.len()).filter(|&i| ids[i] == usize::MAX).collect();
        let lost: Vec<usize> = (0..self.tracks.len())
            .filter(|&i| !matched_track[i] && self.tracks[i].missed > 0)
            .collect();
        if !spare.is_empty() && !lost.is_empty() {
            let size = |t: &Track, o: &BoxFootprint| t.footprint.size_difference_m(o);
            let cost: Vec<f64> = spare
                .iter()
                .flat_map(|&o| lost.iter().map(move |&t| (t, o)))
                .map(|(t, o)| {
                    size(&self.tracks[t], &obs[o]) + 1e-3 * dist(&self.tracks[t], &obs[o])
                })
                .collect();
            let asg = hungarian(&cost, spare.len(), lost.len());
            for (k, &col) in asg.iter().enumerate() {
                if col == usize::MAX {
                    continue;
                }
                let (oi, ti) = (spare[k], lost[col]);
                if size(&self.tracks[ti], &obs[oi]) <= self.cfg.reentry_size_tolerance_m {
                    self.apply(ti, &obs[oi]);
                    matched_track[ti] = true;
                    ids[oi] = self.tracks[ti].id;
                    events.push(TrackEvent::Reentered {
                        id: ids[oi],
                        obs: oi,
                    });
                }
            }
        }
        for (ti, t) in self.tracks.iter_mut().enumerate() {
            if !matched_track[ti] {
                if t.missed == 0 {
                    events.push(TrackEvent::Vanished { id: t.id });
                }
                t.missed = t.missed.saturating_add(1);
            }
        }
        let max_missed = self.cfg.max_missed;
        self.tracks.retain(|t| t.missed <= max_missed);
        for (oi, o) in obs.iter().enumerate() {
            if ids[oi] == usize::MAX {
                let id = self.next_id;
                self.next_id += 1;
                self.tracks.push(Track {
                    id,
                    footprint: *o,
                    missed: 0,
                });
                ids[oi] = id;
                events.push(TrackEvent::Appeared { id, obs: oi });
            }
        }
        self.tracks.sort_by_key(|t| t.id);
        (ids, events)
    }

    fn apply(&mut self, ti: usize, o: &BoxFootprint) {
        let t = &mut self.tracks[ti];
        let period = o.symmetry_rad(self.cfg.square_tolerance_m);
        let mut s = *o;
        s.pose.theta_rad = continue_angle(o.pose.theta_rad, t.footprint.pose.theta_rad, period);
        t.footprint = s;
        t.missed = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn brute(cost: &[f64], n: usize) -> f64 {
        fn rec(cost: &[f64], n: usize, row: usize, used: &mut Vec<bool>) -> f64 {
            if row == n {
                return 0.0;
            }
            let mut best = f64::INFINITY;
            for c in 0..n {
                if !used[c] {
                    used[c] = true;
                    best = best.min(cost[row * n + c] + rec(cost, n, row + 1, used));
                    used[c] = false;
                }
            }
            best
        }
        rec(cost, n, 0, &mut vec![false; n])
    }

    #[test]
    fn hungarian_matches_brute_force() {
        let mut s = 12345u64;
        for n in 1..=6 {
            for _ in 0..20 {
                let cost: Vec<f64> = (0..n * n)
                    .map(|_| {
                        s = s
                            .wrapping_mul(6364136223846793005)
                            .wrapping_add(1442695040888963407);
                        (s >> 33) as f64 / 1e6
                    })
                    .collect();
                let a = hungarian(&cost, n, n);
                let total: f64 = a.iter().enumerate().map(|(r, &c)| cost[r * n + c]).sum();
                assert!((total - brute(&cost, n)).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn rectangular_leaves_the_farthest_out() {
        // Two tracks, three observations: the one far from both stays unmatched.
        let cost = [0.01, 0.5, 0.9, 0.6, 0.02, 0.8];
        let a = hungarian(&cost, 2, 3);
        assert_eq!(a, vec![0, 1]);
        let t: Vec<f64> = vec![0.01, 0.6, 0.5, 0.02, 0.9, 0.8];
        let b = hungarian(&t, 3, 2);
        assert_eq!(b, vec![0, 1, usize::MAX]);
    }

    fn o(x: f64, y: f64, th: f64, l: f64, w: f64) -> BoxFootprint {
        BoxFootprint::new(slp_hal::PlanarPose::new(x, y, th), l, w)
    }

    #[test]
    fn angle_continuity_and_reentry() {
        let mut t = Tracker::new(TrackerConfig::default());
        let (ids, _) = t.update(&[o(0.4, 0.0, 1.5, 0.1, 0.06), o(0.5, 0.1, 0.2, 0.08, 0.08)]);
        assert_eq!(ids, vec![0, 1]);
        // The rectangle's angle wraps to -1.6; the square's by pi/2.
        let (ids, _) = t.update(&[
            o(0.51, 0.1, 0.2 - std::f64::consts::FRAC_PI_2, 0.08, 0.08),
            o(0.41, 0.0, -1.60, 0.1, 0.06),
        ]);
        assert_eq!(ids, vec![1, 0]);
        assert!(
            (t.tracks()[0].footprint.pose.theta_rad - (-1.60 + std::f64::consts::PI)).abs() < 1e-9
        );
        assert!((t.tracks()[1].footprint.pose.theta_rad - 0.2).abs() < 1e-3);
        // Box 0 leaves the view, then comes back elsewhere.
        let (ids, ev) = t.update(&[o(0.52, 0.1, 0.2, 0.08, 0.08)]);
        assert_eq!(ids, vec![1]);
        assert!(ev.contains(&TrackEvent::Vanished { id: 0 }));
        let (ids, ev) = t.update(&[
            o(0.52, 0.1, 0.2, 0.08, 0.08),
            o(0.2, -0.3, 0.0, 0.101, 0.06),
        ]);
        assert_eq!(ids, vec![1, 0]);
        assert!(ev.contains(&TrackEvent::Reentered { id: 0, obs: 1 }));
        // A box of a new size is a new id.
        let (ids, _) = t.update(&[
            o(0.52, 0.1, 0.2, 0.08, 0.08),
            o(0.2, -0.3, 0.0, 0.101, 0.06),
            o(0.3, 0.3, 0.0, 0.15, 0.04),
        ]);
        assert_eq!(ids, vec![1, 0, 2]);
    }

    #[test]
    fn equal_boxes_swapping_near_each_other_keep_ids() {
        let mut t = Tracker::new(TrackerConfig::default());
        let (a, b) = ((0.40, 0.0), (0.50, 0.0));
        t.update(&[o(a.0, a.1, 0.0, 0.08, 0.05), o(b.0, b.1, 0.0, 0.08, 0.05)]);
        // They pass each other in 10 small steps (reported in shuffled order).
        for k in 1..=10 {
            let s = f64::from(k) / 10.0;
            let p0 = (0.40 + 0.1 * s, 0.03 * (s * std::f64::consts::PI).sin());
            let p1 = (0.50 - 0.1 * s, -0.03 * (s * std::f64::consts::PI).sin());
            let obs = [
                o(p1.0, p1.1, 0.0, 0.08, 0.05),
                o(p0.0, p0.1, 0.0, 0.08, 0.05),
            ];
            let (ids, _) = t.update(&obs);
            assert_eq!(ids, vec![1, 0], "step {k}");
        }
    }
}
