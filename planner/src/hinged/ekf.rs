//! The pair's iterated EKF on its four log-dampings, and the bounds it keeps them within.

use nalgebra::{DVector, Matrix4};
use serde::{Deserialize, Serialize};
use slp_hal::PlanarPose;

use super::pair::{HingedPair, PairOutcome, PairPush, wrap};
use crate::error::{PlannerError, finite, positive};
use crate::kalman::{NormalEquations, add_drift};
use crate::learner::{Noise, Observation};
use crate::push::BoxSize;
use crate::viscous::Viscous;

/// An observed outcome of a pair push: both boxes' poses after it and, when estimated, the mean
/// pusher force.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PairObservation {
    /// Both boxes' poses after the push.
    pub poses: [PlanarPose; 2],
    /// Mean pusher force magnitude, N; `None` without a force estimate.
    pub mean_force_n: Option<f64>,
}

impl PairObservation {
    /// The single-box [`Observation`] of box `i`.
    #[must_use]
    pub fn of_box(&self, i: usize) -> Observation {
        Observation {
            pose: self.poses[i.min(1)],
            mean_force_n: self.mean_force_n,
        }
    }
}

/// A pair's parameter estimate with its uncertainty.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PairEstimate {
    /// The current parameters (the scale is only meaningful once `force_seen`).
    pub params: [Viscous; 2],
    /// `c_i = sqrt(alpha2_i / alpha1_i)`, metres.
    pub c_m: [f64; 2],
    /// One standard deviation of each `c_i`, metres (first order).
    pub c_std_m: [f64; 2],
    /// `alpha1_1 / alpha1_0`: how much the other box resists relative to the first; the
    /// kinematics observe it.
    pub alpha1_ratio: f64,
    /// One standard deviation of `ln(alpha1_1 / alpha1_0)`.
    pub ln_ratio_std: f64,
    /// Whether a force has been observed (else the common scale is the prior's).
    pub force_seen: bool,
    /// Updates applied.
    pub pushes: usize,
}

/// Gauss-Newton iterations per [`PairEkf`] update.
const PAIR_IEKF_ITERATIONS: usize = 6;

/// Central-difference step of the [`PairEkf`] Jacobian, in log-parameters.
const PAIR_JACOBIAN_STEP: f64 = 1e-4;

/// The iterated EKF on `x = (ln alpha1_0, ln alpha2_0, ln alpha1_1, ln alpha2_1)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PairEkf {
    /// The pair's geometry (its `params` are the estimate's).
    pub pair: HingedPair,
    /// The log-parameters.
    pub x: [f64; 4],
    /// Their covariance.
    pub p: [[f64; 4]; 4],
    /// Observation noise (per box pose; the force's relative noise; per-push drift).
    pub noise: Noise,
    /// Updates applied.
    pub pushes: usize,
    /// Whether a force has been observed.
    pub force_seen: bool,
    /// Whether predictions scale each box's damping with its own speed
    /// ([`HingedPair::coulomb_equivalent`], [`SPEED_SCALING_ITERATIONS`] iterations): the
    /// parameters are then those at 1 m/s, `alpha1_i = mu_i W_i`, `alpha2_i = mu_i W_i c_i^2`,
    /// and what is learned is the Coulomb boxes' friction load and `c`. Off by default (the
    /// plain viscous pair, as [`crate::LogEkf`] for one box).
    #[serde(default)]
    pub speed_scaled: bool,
}

/// Iterations of [`HingedPair::coulomb_equivalent`] in a speed-scaled [`PairEkf`].
pub const SPEED_SCALING_ITERATIONS: usize = 4;

impl PairEkf {
    /// Starts from `pair`'s parameters with a log-normal prior of `prior_log_std` on each.
    ///
    /// # Errors
    /// A non-finite or non-positive prior std or noise.
    pub fn new(pair: HingedPair, prior_log_std: f64, noise: Noise) -> Result<Self, PlannerError> {
        for (name, v) in [
            ("prior_log_std", prior_log_std),
            ("noise.position_m", noise.position_m),
            ("noise.angle_rad", noise.angle_rad),
            ("noise.force_rel", noise.force_rel),
        ] {
            positive(v, name)?;
        }
        finite(noise.drift_log, "noise.drift_log")?;
        let v = prior_log_std * prior_log_std;
        let mut p = [[0.0; 4]; 4];
        for (i, row) in p.iter_mut().enumerate() {
            row[i] = v;
        }
        let m = pair.params;
        Ok(Self {
            pair,
            x: [
                m[0].alpha1.ln(),
                m[0].alpha2.ln(),
                m[1].alpha1.ln(),
                m[1].alpha2.ln(),
            ],
            p,
            noise,
            pushes: 0,
            force_seen: false,
            speed_scaled: false,
        })
    }

    /// Starts from `pair`'s parameters with independent log-normal priors on each box's friction
    /// load `alpha1_i` (`load_log_std`) and on its `c_i` (`c_log_std`): `ln alpha2_i = ln alpha1_i
    /// + 2 ln c_i`, so `var ln alpha1_i = s1^2`, `cov(ln alpha1_i, ln alpha2_i) = s1^2`,
    /// `var ln alpha2_i = s1^2 + 4 sc^2`. For a pair whose loads are unknown (their ratio
    /// decides how the pair bends) while each `c` is known to a footprint's guess: one push
    /// then moves the ratio, not the `c`s (which [`PairEkf::new`]'s equal priors let it fit).
    ///
    /// # Errors
    /// As [`PairEkf::new`], for both stds.
    pub fn with_c_prior(
        pair: HingedPair,
        load_log_std: f64,
        c_log_std: f64,
        noise: Noise,
    ) -> Result<Self, PlannerError> {
        for (name, v) in [("load_log_std", load_log_std), ("c_log_std", c_log_std)] {
            positive(v, name)?;
        }
        let mut f = Self::new(pair, load_log_std, noise)?;
        let (s1, sc) = (load_log_std * load_log_std, c_log_std * c_log_std);
        f.p = [[0.0; 4]; 4];
        for b in 0..2 {
            let (i, j) = (2 * b, 2 * b + 1);
            f.p[i][i] = s1;
            f.p[i][j] = s1;
            f.p[j][i] = s1;
            f.p[j][j] = s1 + 4.0 * sc;
        }
        Ok(f)
    }

    /// Starts from the two boxes' single-box filters (what the executor has learned before it
    /// knew of the hinge): their log-parameters and covariances, block-diagonal.
    ///
    /// # Errors
    /// As [`HingedPair::with_params`].
    pub fn from_single(
        pair: &HingedPair,
        singles: [&crate::learner::LogEkf; 2],
    ) -> Result<Self, PlannerError> {
        let x = [
            singles[0].x[0],
            singles[0].x[1],
            singles[1].x[0],
            singles[1].x[1],
        ];
        let mut p = [[0.0; 4]; 4];
        for (b, s) in singles.iter().enumerate() {
            for i in 0..2 {
                for j in 0..2 {
                    p[2 * b + i][2 * b + j] = s.p[i][j];
                }
            }
        }
        let pair = pair.with_params(params_at(x)?)?;
        Ok(Self {
            pair,
            x,
            p,
            noise: singles[0].noise,
            pushes: singles[0].pushes + singles[1].pushes,
            force_seen: singles[0].force_seen || singles[1].force_seen,
            speed_scaled: false,
        })
    }

    /// The pair at the current estimate.
    #[must_use]
    pub fn model(&self) -> HingedPair {
        self.pair
    }

    /// Predicts a push with the current estimate.
    ///
    /// # Errors
    /// As [`HingedPair::simulate`].
    pub fn predict(&self, push: &PairPush) -> Result<PairOutcome, PlannerError> {
        self.model_for(&self.pair, push)?.simulate(push)
    }

    /// The same filter with speed scaling on or off (see [`PairEkf::speed_scaled`]); the
    /// parameters are kept, so start a speed-scaled filter from parameters at 1 m/s.
    #[must_use]
    pub const fn with_speed_scaling(mut self, on: bool) -> Self {
        self.speed_scaled = on;
        self
    }

    /// The viscous pair that predicts `push` from parameters `pair.params`.
    fn model_for(&self, pair: &HingedPair, push: &PairPush) -> Result<HingedPair, PlannerError> {
        if !self.speed_scaled {
            return Ok(*pair);
        }
        let m = pair.params;
        pair.coulomb_equivalent(
            push,
            [m[0].alpha1, m[1].alpha1],
            [m[0].c_m(), m[1].c_m()],
            SPEED_SCALING_ITERATIONS,
        )
    }

    /// The current estimate.
    #[must_use]
    pub fn estimate(&self) -> PairEstimate {
        let m = self.pair.params;
        let var_ln_c = |i: usize| {
            let (a, b) = (2 * i, 2 * i + 1);
            0.25 * (self.p[a][a] + self.p[b][b] - 2.0 * self.p[a][b])
        };
        let c = [m[0].c_m(), m[1].c_m()];
        PairEstimate {
            params: m,
            c_m: c,
            c_std_m: [
                c[0] * var_ln_c(0).max(0.0).sqrt(),
                c[1] * var_ln_c(1).max(0.0).sqrt(),
            ],
            alpha1_ratio: m[1].alpha1 / m[0].alpha1,
            ln_ratio_std: (self.p[0][0] + self.p[2][2] - 2.0 * self.p[0][2])
                .max(0.0)
                .sqrt(),
            force_seen: self.force_seen,
            pushes: self.pushes,
        }
    }

    /// The predicted measurement (both final poses, and the log force when `with_force`).
    fn measure(
        &self,
        x: [f64; 4],
        push: &PairPush,
        with_force: bool,
    ) -> Result<DVector<f64>, PlannerError> {
        let pair = self.pair.with_params(params_at(x)?)?;
        let out = self.model_for(&pair, push)?.simulate(push)?;
        let mut h = vec![];
        for q in out.poses {
            h.extend([q.x_m, q.y_m, q.theta_rad]);
        }
        if with_force {
            h.push(out.mean_force_n.max(1e-12).ln());
        }
        Ok(DVector::from_vec(h))
    }

    /// Learns from the observed outcome of `push` (iterated EKF; on error the filter is
    /// unchanged).
    ///
    /// # Errors
    /// Bad inputs, a non-finite observation or force, a failed solve or an ill-conditioned
    /// update.
    pub fn update(
        &mut self,
        push: &PairPush,
        observed: &PairObservation,
    ) -> Result<(), PlannerError> {
        self.pair.check_push(push)?;
        for q in observed.poses {
            if !q.is_finite() {
                return Err(PlannerError::NotFinite {
                    what: "observed pose",
                });
            }
        }
        if let Some(f) = observed.mean_force_n {
            finite(f, "observed force")?;
            if f <= 0.0 {
                return Err(PlannerError::IllConditioned {
                    what: "observed force is not positive",
                });
            }
        }
        let with_force = observed.mean_force_n.is_some();
        let rows = if with_force { 7 } else { 6 };
        let mut z = DVector::zeros(rows);
        let mut sigma = DVector::zeros(rows);
        for (i, q) in observed.poses.iter().enumerate() {
            z[3 * i] = q.x_m;
            z[3 * i + 1] = q.y_m;
            z[3 * i + 2] = q.theta_rad;
            sigma[3 * i] = self.noise.position_m;
            sigma[3 * i + 1] = self.noise.position_m;
            sigma[3 * i + 2] = self.noise.angle_rad;
        }
        if let Some(f) = observed.mean_force_n {
            z[6] = f.ln();
            sigma[6] = self.noise.force_rel;
        }
        let residual = |h: &DVector<f64>| {
            let mut r = &z - h;
            for i in [2, 5] {
                r[i] = wrap(r[i]);
            }
            r
        };
        let x0 = self.x;
        let q = self.noise.drift_log * self.noise.drift_log;
        let mut p = self.p;
        add_drift(&mut p, q, 4);
        let pinv =
            Matrix4::from_fn(|i, j| p[i][j])
                .try_inverse()
                .ok_or(PlannerError::IllConditioned {
                    what: "pair EKF: singular prior covariance",
                })?;
        let pinv: [[f64; 4]; 4] = std::array::from_fn(|i| std::array::from_fn(|j| pinv[(i, j)]));
        let mut xi = x0;
        let mut info = None;
        for _ in 0..PAIR_IEKF_ITERATIONS {
            let r = residual(&self.measure(xi, push, with_force)?);
            let mut jac = [[0.0; 4]; 7];
            for k in 0..4 {
                let mut up = xi;
                let mut dn = xi;
                up[k] += PAIR_JACOBIAN_STEP;
                dn[k] -= PAIR_JACOBIAN_STEP;
                let d = residual(&self.measure(dn, push, with_force)?)
                    - residual(&self.measure(up, push, with_force)?);
                for (row, dr) in jac.iter_mut().zip(d.iter()) {
                    row[k] = dr / (2.0 * PAIR_JACOBIAN_STEP);
                }
            }
            let mut ne = NormalEquations::at_prior(pinv, xi, x0);
            for (k, row) in jac.iter().enumerate().take(rows) {
                ne.add_row(row, r[k], sigma[k]);
            }
            let a = Matrix4::from_fn(|i, j| ne.a[i][j]);
            let step = a.try_inverse().ok_or(PlannerError::IllConditioned {
                what: "pair EKF: singular information matrix",
            })? * nalgebra::Vector4::from(ne.g);
            let next: [f64; 4] = std::array::from_fn(|i| xi[i] + step[i]);
            if !next.iter().all(|v| v.is_finite()) {
                return Err(PlannerError::IllConditioned {
                    what: "pair EKF: non-finite update",
                });
            }
            xi = next;
            info = Some(a);
        }
        let posterior = info
            .and_then(|a| a.try_inverse())
            .ok_or(PlannerError::IllConditioned {
                what: "pair EKF: singular posterior information",
            })?;
        // Symmetrise against round-off.
        let p: [[f64; 4]; 4] = std::array::from_fn(|i| {
            std::array::from_fn(|j| 0.5 * (posterior[(i, j)] + posterior[(j, i)]))
        });
        let x = project_bounds(xi, &p, self.pair.sizes);
        let pair = self.pair.with_params(params_at(x)?)?;
        self.pair = pair;
        self.x = x;
        self.p = p;
        self.pushes += 1;
        self.force_seen |= with_force;
        Ok(())
    }
}

/// The largest `c` a box's friction can have: its half diagonal. `c^2 = alpha2 / alpha1` is the
/// pressure-weighted mean of `r^2` over the footprint for viscous friction (the mean of `r` for
/// Coulomb friction), `r` the distance from the centre, and no point of the footprint is
/// farther than a corner.
#[must_use]
pub fn c_bound_m(size: BoxSize) -> f64 {
    0.5 * size.length_m.hypot(size.width_m)
}

/// The smallest `c` a [`PairEkf`] keeps for a box: half the `c` of uniform pressure over its
/// footprint (`sqrt((l^2 + w^2) / 12)`), which is uniform pressure over the footprint's middle
/// half. This is a prior on flat-bottomed boxes, not a law: a rigid box's pressure may in
/// principle gather at a point. Without it a pair member whose turning the pushes hardly
/// observe drifts to a `c` of millimetres, a box that in the model turns about any push, for
/// which the planner finds no plan (`docs/planner-notes.md`).
#[must_use]
pub fn c_lower_bound_m(size: BoxSize) -> f64 {
    0.5 * (size.length_m.powi(2) + size.width_m.powi(2)).sqrt() / 12f64.sqrt()
}

/// The largest friction load ratio `alpha1_1 / alpha1_0` (and its inverse) a [`PairEkf`]
/// keeps. The task's boxes have box-table friction 0.2 to 0.8 and masses 0.2 to 0.6 kg (the
/// issue's range; `slp gen` draws from it), so `mu W` differs by at most 12 times between two
/// boxes; the viscous equivalent of a pair's push spreads that further with the two boxes'
/// different speeds, hence the margin. Without the bound, a pair whose pushes hardly move one
/// box lets the ratio run away along the direction the pushes do not observe, and a runaway
/// ratio leaves the planner without a plan (`docs/planner-notes.md`).
pub const PAIR_LOAD_RATIO_BOUND: f64 = 30.0;

/// Log-parameters `x` (`ln alpha1`, `ln alpha2` per box) brought within the pair's bounds:
/// each box's `c` between [`c_lower_bound_m`] and [`c_bound_m`] of its footprint
/// (`2 ln c_min_i <= ln alpha2_i - ln alpha1_i <= 2 ln c_max_i`) and the load ratio within [`PAIR_LOAD_RATIO_BOUND`] either way
/// (`|ln alpha1_1 - ln alpha1_0| <= ln R`). A violated bound is met by projecting the estimate
/// onto it in the metric of the covariance `p` (the constrained Kalman filter's estimate
/// projection: `x - p d (d^T x - b) / (d^T p d)`, `d` the constraint's direction), so the
/// correction is spread over the parameters as their correlation says; the covariance is kept.
/// One projection can break another bound through the correlations, so they are applied in
/// turn until none is exceeded.
fn project_bounds(mut x: [f64; 4], p: &[[f64; 4]; 4], sizes: [BoxSize; 2]) -> [f64; 4] {
    let ln_r = PAIR_LOAD_RATIO_BOUND.ln();
    let hi = |b: usize| 2.0 * c_bound_m(sizes[b]).ln();
    let lo = |b: usize| 2.0 * c_lower_bound_m(sizes[b]).ln();
    // (i, j, b): x[j] - x[i] <= b.
    let bounds = [
        (0, 1, hi(0)),
        (2, 3, hi(1)),
        (1, 0, -lo(0)),
        (3, 2, -lo(1)),
        (0, 2, ln_r),
        (2, 0, ln_r),
    ];
    for _ in 0..8 {
        let mut moved = false;
        for &(i, j, b) in &bounds {
            let excess = (x[j] - x[i]) - b;
            if excess.is_nan() || excess <= 0.0 {
                continue;
            }
            // d = e_j - e_i; p d and d^T p d.
            let pd: [f64; 4] = std::array::from_fn(|r| p[r][j] - p[r][i]);
            let dpd = pd[j] - pd[i];
            if dpd > 1e-12 && pd.iter().all(|v| v.is_finite()) {
                for (xr, pr) in x.iter_mut().zip(pd) {
                    *xr -= pr * excess / dpd;
                }
            } else {
                x[j] -= excess;
            }
            // Exactly on the bound (round-off aside).
            let left = (x[j] - x[i]) - b;
            if left > 0.0 {
                x[j] -= left;
            }
            moved = true;
        }
        if !moved {
            break;
        }
    }
    // Where the projections in turn have not settled: the ratio through `alpha1_1`, then each
    // `c` through its `alpha2` (which the ratio does not involve), so every bound holds (the
    // lower bound is below the upper one for every footprint: 0.29 of the half diagonal).
    if x.iter().all(|v| v.is_finite()) {
        x[2] = x[2].clamp(x[0] - ln_r, x[0] + ln_r);
        for b in 0..2 {
            x[2 * b + 1] = x[2 * b + 1].clamp(x[2 * b] + lo(b), x[2 * b] + hi(b));
        }
    }
    x
}

fn params_at(x: [f64; 4]) -> Result<[Viscous; 2], PlannerError> {
    Ok([
        Viscous::new(x[0].exp(), x[1].exp())?,
        Viscous::new(x[2].exp(), x[3].exp())?,
    ])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::push::{Edge, PusherMotion};

    const SIZES: [BoxSize; 2] = [
        BoxSize {
            length_m: 0.08,
            width_m: 0.05,
        },
        BoxSize {
            length_m: 0.06,
            width_m: 0.04,
        },
    ];

    /// `ln alpha1`, `ln alpha2` of a box with load `alpha1` and `c`.
    fn logs(alpha1: f64, c: f64) -> [f64; 2] {
        [alpha1.ln(), (alpha1 * c * c).ln()]
    }

    fn c_of(x: &[f64; 4], b: usize) -> f64 {
        (0.5 * (x[2 * b + 1] - x[2 * b])).exp()
    }

    #[test]
    fn a_c_within_the_footprint_is_left_alone() {
        let p = [
            [0.3, 0.1, 0.0, 0.0],
            [0.1, 0.5, 0.0, 0.0],
            [0.0, 0.0, 0.3, 0.2],
            [0.0, 0.0, 0.2, 0.4],
        ];
        let [a, b] = logs(100.0, 0.9 * c_bound_m(SIZES[0]));
        let [c, d] = logs(300.0, 0.02);
        let x = [a, b, c, d];
        assert_eq!(project_bounds(x, &p, SIZES), x);
    }

    /// A covariance of the four log parameters with every pair correlated (eigenvalues 0.042 to
    /// 1.08).
    const CORRELATED: [[f64; 4]; 4] = [
        [0.35, 0.25, 0.2, 0.1],
        [0.25, 0.55, 0.1, 0.3],
        [0.2, 0.1, 0.35, 0.25],
        [0.1, 0.3, 0.25, 0.55],
    ];

    /// Equal variances, no correlation.
    const UNCORRELATED: [[f64; 4]; 4] = [
        [0.25, 0.0, 0.0, 0.0],
        [0.0, 0.25, 0.0, 0.0],
        [0.0, 0.0, 0.25, 0.0],
        [0.0, 0.0, 0.0, 0.25],
    ];

    /// A `c` beyond the half diagonal ends on it, the correction split between `alpha1` and
    /// `alpha2` as the covariance says (equal variances, no correlation: half each way), the
    /// other box untouched when uncorrelated.
    #[test]
    fn a_c_beyond_the_footprint_is_projected_onto_it() {
        let bound = c_bound_m(SIZES[1]);
        assert!((bound - 0.5 * 0.06_f64.hypot(0.04)).abs() < 1e-15);
        let p = UNCORRELATED;
        let [a, b] = logs(100.0, 0.02);
        let [c, d] = logs(300.0, 6.0 * bound);
        let x = project_bounds([a, b, c, d], &p, SIZES);
        assert_eq!([x[0], x[1]], [a, b]);
        assert!(
            (c_of(&x, 1) - bound).abs() < 1e-12 * bound,
            "{}",
            c_of(&x, 1)
        );
        let excess = (d - c) - 2.0 * bound.ln();
        assert!((x[2] - (c + 0.5 * excess)).abs() < 1e-12);
        assert!((x[3] - (d - 0.5 * excess)).abs() < 1e-12);
    }

    /// Correlated boxes: projecting one moves the other, and the result has both within their
    /// bounds; a degenerate covariance still gives the bound.
    #[test]
    fn correlated_and_degenerate_projections_end_within_the_bounds() {
        let p = CORRELATED;
        let [a, b] = logs(100.0, 4.0 * c_bound_m(SIZES[0]));
        let [c, d] = logs(50.0, 3.0 * c_bound_m(SIZES[1]));
        for cov in [p, [[0.0; 4]; 4]] {
            let x = project_bounds([a, b, c, d], &cov, SIZES);
            for (i, size) in SIZES.iter().enumerate() {
                let bound = c_bound_m(*size);
                assert!(
                    c_of(&x, i) <= bound * (1.0 + 1e-12),
                    "box {i}: {}",
                    c_of(&x, i)
                );
                assert!(c_of(&x, i) > 0.5 * bound, "box {i}: {}", c_of(&x, i));
            }
            assert!(x.iter().all(|v| v.is_finite()));
        }
    }

    /// A `c` below the lower bound ends on it, the correction split as the covariance says;
    /// the bounds are ordered for any footprint.
    #[test]
    fn a_c_below_the_prior_is_projected_onto_it() {
        for s in [SIZES[0], SIZES[1], BoxSize::new(0.3, 0.001)] {
            assert!(c_lower_bound_m(s) < 0.3 * c_bound_m(s));
        }
        let lo = c_lower_bound_m(SIZES[0]);
        assert!(
            (lo - 0.5 * (0.08_f64.powi(2) + 0.05_f64.powi(2)).sqrt() / 12f64.sqrt()).abs() < 1e-15
        );
        let p = UNCORRELATED;
        // (Both loads alike: the ratio's bound stays out of it.)
        let [a, b] = logs(100.0, 1e-3);
        let [c, d] = logs(100.0, 0.02);
        let x = project_bounds([a, b, c, d], &p, SIZES);
        assert!((c_of(&x, 0) - lo).abs() < 1e-12 * lo, "{}", c_of(&x, 0));
        let short = 2.0 * lo.ln() - (b - a);
        assert!((x[0] - (a - 0.5 * short)).abs() < 1e-12);
        assert!((x[1] - (b + 0.5 * short)).abs() < 1e-12);
        assert_eq!([x[2], x[3]], [c, d]);
    }

    /// A load ratio beyond the bound, either way, ends on it; with a correlated covariance the
    /// `c`s stay within their bounds too, and a ratio within the bound is left alone.
    #[test]
    fn a_runaway_load_ratio_is_projected_onto_its_bound() {
        let p = CORRELATED;
        let c = 0.9 * c_bound_m(SIZES[0]).min(c_bound_m(SIZES[1]));
        let ratio = |x: &[f64; 4]| (x[2] - x[0]).exp();
        for (r, want) in [
            (1e6, PAIR_LOAD_RATIO_BOUND),
            (1e-6, 1.0 / PAIR_LOAD_RATIO_BOUND),
        ] {
            for cov in [p, [[0.0; 4]; 4]] {
                let [a, b] = logs(0.2, c);
                let [e, d] = logs(0.2 * r, c);
                let x = project_bounds([a, b, e, d], &cov, SIZES);
                assert!((ratio(&x) / want - 1.0).abs() < 1e-9, "{r}: {}", ratio(&x));
                for (i, size) in SIZES.iter().enumerate() {
                    assert!(c_of(&x, i) <= c_bound_m(*size) * (1.0 + 1e-12), "box {i}");
                }
            }
        }
        let [a, b] = logs(100.0, c);
        let [e, d] = logs(100.0 * 0.5 * PAIR_LOAD_RATIO_BOUND, c);
        assert_eq!(project_bounds([a, b, e, d], &p, SIZES), [a, b, e, d]);
    }

    /// Observations of a pair whose second box turns as no box of its footprint can (`c` six
    /// times its half diagonal: hardly at all): the filter's `c` for it goes up to the bound and
    /// no farther.
    #[test]
    fn the_pair_filter_never_learns_a_c_beyond_the_footprint() {
        let anchors = [[0.045, 0.0], [-0.035, 0.0]];
        let v = |alpha1: f64, c: f64| Viscous::new(alpha1, alpha1 * c * c).expect("viscous");
        let truth = HingedPair::new(
            SIZES,
            anchors,
            [v(100.0, 0.025), v(100.0, 6.0 * c_bound_m(SIZES[1]))],
        )
        .expect("pair");
        let guess =
            HingedPair::new(SIZES, anchors, [v(100.0, 0.025), v(100.0, 0.02)]).expect("pair");
        let mut f = PairEkf::with_c_prior(guess, 1.0, 0.25, Noise::default()).expect("filter");
        let start = [
            PlanarPose::new(0.4, 0.0, 0.0),
            PlanarPose::new(0.48, 0.0, 0.3),
        ];
        let start = [start[0], truth.other_pose(0, &start[0], 0.3)];
        let bound = c_bound_m(SIZES[1]);
        let mut highest: f64 = 0.0;
        for (k, (edge, offset_m)) in [
            (Edge::NegY, 0.02),
            (Edge::PosY, -0.02),
            (Edge::NegY, 0.03),
            (Edge::NegX, 0.01),
        ]
        .into_iter()
        .enumerate()
        {
            let push = PairPush {
                start,
                pushed: 0,
                edge,
                offset_m,
                motion: PusherMotion::BodyNormal { speed_m_s: 0.02 },
                duration_s: 1.5,
                pusher_radius_m: 0.015,
            };
            let seen = truth.simulate(&push).expect("truth");
            f.update(
                &push,
                &PairObservation {
                    poses: seen.poses,
                    mean_force_n: None,
                },
            )
            .unwrap_or_else(|e| panic!("update {k}: {e}"));
            let c = f.estimate().c_m[1];
            assert!(c <= bound * (1.0 + 1e-9), "push {k}: c {c} beyond {bound}");
            highest = highest.max(c);
        }
        // It did learn that the box resists turning: c went up from its 20 mm guess.
        assert!(highest > 0.9 * bound, "highest c {highest}, bound {bound}");
    }
}
