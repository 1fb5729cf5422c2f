//! The measurement-update core of the planner's Kalman filters ([`crate::LogEkf`],
//! [`crate::ShiftEkf`], [`crate::LearnedLoadShift`], [`crate::PairEkf`]): the process noise added
//! to a prior before an update, the Gauss-Newton normal equations of an iterated EKF in
//! information form (the MAP cost of the Gaussian prior and independent Gaussian measurement
//! rows, linearised at the iterate), and the damping of its steps.
//!
//! All four build their normal equations here and differ only in their states, rows and step
//! rules.

/// `p` with the process noise `q` (a variance per update) added to its first `n` diagonal
/// entries (the states that drift; `n` at most `N`).
pub(crate) fn add_drift<const N: usize>(p: &mut [[f64; N]; N], q: f64, n: usize) {
    for (i, row) in p.iter_mut().enumerate().take(n) {
        row[i] += q;
    }
}

/// The factor a Gauss-Newton step of length `len` is scaled by: 1, or `max / len` for a
/// longer step (a step beyond `max` is the linearisation talking, not the data).
pub(crate) fn damping(len: f64, max: f64) -> f64 {
    if len > max { max / len } else { 1.0 }
}

/// The normal equations `a dx = g` of the MAP cost linearised at an iterate `x`: the prior's
/// information `P^-1` plus `h^T w h` per measurement row, and the gradient `-P^-1 (x - x0)`
/// plus `h^T w r` per row (`w = 1 / sigma^2`, `r` the row's residual at `x`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct NormalEquations<const N: usize> {
    /// The information matrix.
    pub(crate) a: [[f64; N]; N],
    /// The gradient.
    pub(crate) g: [f64; N],
}

impl<const N: usize> NormalEquations<N> {
    /// The prior's part at the iterate `x`, for a prior of mean `x0` and information `pinv`.
    pub(crate) fn at_prior(pinv: [[f64; N]; N], x: [f64; N], x0: [f64; N]) -> Self {
        let dx: [f64; N] = std::array::from_fn(|j| x[j] - x0[j]);
        let g = std::array::from_fn(|i| {
            let mut s = pinv[i][0] * dx[0];
            for j in 1..N {
                s += pinv[i][j] * dx[j];
            }
            -s
        });
        Self { a: pinv, g }
    }

    /// Adds one measurement row: Jacobian `h` of the prediction, residual `r` (observed minus
    /// predicted), standard deviation `sigma`.
    pub(crate) fn add_row(&mut self, h: &[f64; N], r: f64, sigma: f64) {
        let w = 1.0 / (sigma * sigma);
        for i in 0..N {
            self.g[i] += h[i] * w * r;
            for j in 0..N {
                self.a[i][j] += h[i] * w * h[j];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_row_moves_the_mean_by_the_kalman_gain() {
        // Scalar state, prior variance 4, one measurement of variance 1 with residual 1: the
        // Kalman update moves the mean by 4 / (4 + 1) and leaves the variance 4 / 5.
        let mut ne = NormalEquations::at_prior([[0.25]], [0.0], [0.0]);
        ne.add_row(&[1.0], 1.0, 1.0);
        let dx = ne.g[0] / ne.a[0][0];
        assert!((dx - 0.8).abs() < 1e-15, "{dx}");
        assert!((1.0 / ne.a[0][0] - 0.8).abs() < 1e-15);
        // Away from the prior mean the prior pulls back.
        let ne = NormalEquations::at_prior([[2.0, 0.0], [0.0, 1.0]], [1.0, -2.0], [0.0, 0.0]);
        assert_eq!(ne.g, [-2.0, 2.0]);
    }

    #[test]
    fn drift_goes_to_the_drifting_states_only_and_steps_are_damped() {
        let mut p = [[1.0, 0.5, 0.0], [0.5, 1.0, 0.0], [0.0, 0.0, 1.0]];
        add_drift(&mut p, 0.25, 2);
        assert_eq!(p, [[1.25, 0.5, 0.0], [0.5, 1.25, 0.0], [0.0, 0.0, 1.0]]);
        assert_eq!(damping(1.0, 2.0), 1.0);
        assert_eq!(damping(4.0, 2.0), 0.5);
    }
}
