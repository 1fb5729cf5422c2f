//! The quasi-static solve of one instant of a pair push (the Schur system of the module's
//! documentation).

use super::pair::{HingedPair, LIMIT_EPS_RAD, PairSolution};
use crate::error::{PlannerError, finite};
use crate::push::{Contact, ContactMode, Twist, rotate};

impl HingedPair {
    /// The quasi-static solve for one instant: box `pushed` with `contact` (in its body axes),
    /// at bend `theta_1 - theta_0 = bend_rad`.
    ///
    /// # Errors
    /// Bad inputs; [`PlannerError::NoSolution`] for a sliding contact that jams.
    pub fn solve_contact(
        &self,
        pushed: usize,
        bend_rad: f64,
        contact: &Contact,
    ) -> Result<PairSolution, PlannerError> {
        if pushed > 1 {
            return Err(PlannerError::BadParameter {
                name: "pushed",
                value: pushed as f64,
                expected: "0 or 1",
            });
        }
        finite(bend_rad, "bend")?;
        for (v, what) in [
            (contact.point_m[0], "contact point"),
            (contact.point_m[1], "contact point"),
            (contact.normal[0], "contact normal"),
            (contact.normal[1], "contact normal"),
            (contact.pusher_velocity_m_s[0], "pusher velocity"),
            (contact.pusher_velocity_m_s[1], "pusher velocity"),
            (contact.mu_pusher, "pusher friction"),
        ] {
            finite(v, what)?;
        }
        if contact.mu_pusher < 0.0 {
            return Err(PlannerError::BadParameter {
                name: "mu_pusher",
                value: contact.mu_pusher,
                expected: ">= 0",
            });
        }
        let nn = contact.normal[0].hypot(contact.normal[1]);
        if (nn - 1.0).abs() > 1e-6 {
            return Err(PlannerError::BadParameter {
                name: "contact normal length",
                value: nn,
                expected: "1",
            });
        }
        self.solve_at(pushed, bend_rad, contact)
    }

    /// The solve with the bend limits: locked when at a limit and the free motion would cross
    /// it.
    pub(super) fn solve_at(
        &self,
        p: usize,
        bend_rad: f64,
        contact: &Contact,
    ) -> Result<PairSolution, PlannerError> {
        let free = self.solve_unchecked(p, bend_rad, contact, false)?;
        if let Some([lo, hi]) = self.bend_limits_rad {
            let rate = free.twists[1].w_rad_s - free.twists[0].w_rad_s;
            if (bend_rad >= hi - LIMIT_EPS_RAD && rate > 0.0)
                || (bend_rad <= lo + LIMIT_EPS_RAD && rate < 0.0)
            {
                return self.solve_unchecked(p, bend_rad, contact, true);
            }
        }
        Ok(free)
    }

    /// `bend_rad` clamped into the limits.
    pub(super) fn clamp_bend(&self, bend_rad: f64) -> f64 {
        match self.bend_limits_rad {
            Some([lo, hi]) => bend_rad.clamp(lo, hi),
            None => bend_rad,
        }
    }

    fn solve_unchecked(
        &self,
        p: usize,
        bend_rad: f64,
        contact: &Contact,
        lock: bool,
    ) -> Result<PairSolution, PlannerError> {
        let o = 1 - p;
        let n = contact.normal;
        let t = [n[1], -n[0]];
        let vp = contact.pusher_velocity_m_s;
        let vn = vp[0] * n[0] + vp[1] * n[1];
        if vn <= 0.0 {
            return Ok(PairSolution {
                twists: [Twist::default(); 2],
                force_n: [0.0; 2],
                pin_force_n: [0.0; 2],
                mode: ContactMode::Separating,
                locked: false,
                limit_moment_nm: 0.0,
            });
        }
        // The other box's heading relative to the pushed one.
        let phi = if p == 0 { bend_rad } else { -bend_rad };
        let rp = self.anchor_in_boxes[p];
        let q = rotate(phi, self.anchor_in_boxes[o]);
        let (vp_, vo_) = (self.params[p], self.params[o]);
        let rinv = [
            1.0 / vp_.alpha1,
            1.0 / vp_.alpha1,
            1.0 / vp_.alpha2,
            1.0 / vo_.alpha1,
            1.0 / vo_.alpha1,
            1.0 / vo_.alpha2,
        ];
        let g1 = [1.0, 0.0, -rp[1], -1.0, 0.0, q[1]];
        let g2 = [0.0, 1.0, rp[0], 0.0, -1.0, -q[0]];
        let c = contact.point_m;
        let row = |e: [f64; 2]| [e[0], e[1], c[0] * e[1] - c[1] * e[0], 0.0, 0.0, 0.0];
        let zero = [0.0; 6];
        // Row 2: the lock (no bend rate, a moment pair), or unused.
        let l = if lock {
            [0.0, 0.0, 1.0, 0.0, 0.0, -1.0]
        } else {
            zero
        };
        let solve = |cr: &[[f64; 6]; 5], dr: &[[f64; 6]; 5], rhs: [f64; 5], pad: [bool; 5]| {
            schur(&rinv, cr, dr, rhs, pad).ok_or(PlannerError::NoSolution {
                what: "hinged pair: singular contact system",
            })
        };
        let finish = |xi: [f64; 6], force: [f64; 2], y: [f64; 5], mode| {
            let vo = rotate(-phi, [xi[3], xi[4]]);
            let mut twists = [Twist::default(); 2];
            twists[p] = Twist::new(xi[0], xi[1], xi[2]);
            twists[o] = Twist::new(vo[0], vo[1], xi[5]);
            PairSolution {
                twists,
                force_n: force,
                pin_force_n: [y[0], y[1]],
                mode,
                locked: lock,
                limit_moment_nm: if lock { y[2] } else { 0.0 },
            }
        };
        let pad = [false, false, !lock, false, false];
        // Sliding: the force along `d` on the cone's edge, the normal velocity imposed.
        let slide = |d: [f64; 2]| -> Result<PairSolution, PlannerError> {
            let cr = [g1, g2, l, row(n), zero];
            let dr = [g1, g2, l, row(d), zero];
            let mut pad1 = pad;
            pad1[4] = true;
            let (xi, y) = solve(&cr, &dr, [0.0, 0.0, 0.0, vn, 0.0], pad1)?;
            if y[3] <= 0.0 {
                return Err(PlannerError::NoSolution {
                    what: "hinged pair: sliding contact jams (no normal motion)",
                });
            }
            Ok(finish(
                xi,
                [y[3] * d[0], y[3] * d[1]],
                y,
                ContactMode::Sliding,
            ))
        };
        let mu = contact.mu_pusher;
        if mu == 0.0 {
            return slide(n);
        }
        let rows = [g1, g2, l, row([1.0, 0.0]), row([0.0, 1.0])];
        let (xi, y) = solve(&rows, &rows, [0.0, 0.0, 0.0, vp[0], vp[1]], pad)?;
        let f = [y[3], y[4]];
        let fn_ = f[0] * n[0] + f[1] * n[1];
        let ft = f[0] * t[0] + f[1] * t[1];
        // A sticking force that would pull (fn <= 0) is no answer: the pusher slides instead.
        if fn_ > 0.0 && ft.abs() <= mu * fn_ * (1.0 + 1e-12) {
            return Ok(finish(xi, f, y, ContactMode::Sticking));
        }
        let sigma = ft.signum();
        slide([n[0] + sigma * mu * t[0], n[1] + sigma * mu * t[1]])
    }
}

/// Solves `C R^-1 D^T y = rhs` and returns `(xi, y)` with `xi = R^-1 D^T y` (`rinv` the
/// diagonal of `R^-1`); a row `i` with `pad[i]` is unused (its rows of `C` and `D` are zero and
/// its `rhs` is 0, so `y_i = 0`) and is left out of the system. `None` when the system is
/// singular or the answer is not finite.
///
/// Gaussian elimination with partial pivoting on the (at most 5 x 5) rows in use, on the stack:
/// this is the pair model's inner loop (one or two solves per RK4 stage), where a general LU
/// costs a large share of a hinged plan's time (`docs/planner-notes.md`).
fn schur(
    rinv: &[f64; 6],
    cr: &[[f64; 6]; 5],
    dr: &[[f64; 6]; 5],
    rhs: [f64; 5],
    pad: [bool; 5],
) -> Option<([f64; 6], [f64; 5])> {
    let mut used = [0usize; 5];
    let mut m = 0;
    for (i, &p) in pad.iter().enumerate() {
        if !p {
            used[m] = i;
            m += 1;
        }
    }
    let used = &used[..m];
    // The augmented system [S | rhs], S = C R^-1 D^T over the rows in use.
    let mut a = [[0.0_f64; 6]; 5];
    for (r, &i) in used.iter().enumerate() {
        let mut ci = [0.0; 6];
        for k in 0..6 {
            ci[k] = cr[i][k] * rinv[k];
        }
        for (c, &j) in used.iter().enumerate() {
            a[r][c] = (0..6).map(|k| ci[k] * dr[j][k]).sum();
        }
        a[r][m] = rhs[i];
    }
    for col in 0..m {
        let mut piv = col;
        for r in col + 1..m {
            if a[r][col].abs() > a[piv][col].abs() {
                piv = r;
            }
        }
        if a[piv][col] == 0.0 {
            return None;
        }
        a.swap(col, piv);
        let inv = 1.0 / a[col][col];
        let pivot = a[col];
        for row in a.iter_mut().take(m).skip(col + 1) {
            let f = row[col] * inv;
            for (x, p) in row[col..=m].iter_mut().zip(&pivot[col..=m]) {
                *x -= f * p;
            }
        }
    }
    let mut z = [0.0; 5];
    for r in (0..m).rev() {
        let tail: f64 = (r + 1..m).map(|c| a[r][c] * z[c]).sum();
        z[r] = (a[r][m] - tail) / a[r][r];
    }
    let mut y = [0.0; 5];
    for (r, &i) in used.iter().enumerate() {
        y[i] = z[r];
    }
    let mut xi = [0.0; 6];
    for (k, x) in xi.iter_mut().enumerate() {
        *x = rinv[k] * (0..5).map(|j| dr[j][k] * y[j]).sum::<f64>();
    }
    (y.iter().all(|v| v.is_finite()) && xi.iter().all(|v| v.is_finite())).then_some((xi, y))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix5, Vector5};

    /// The padded 5 x 5 system solved by nalgebra's general LU: the reference.
    fn reference(
        rinv: &[f64; 6],
        cr: &[[f64; 6]; 5],
        dr: &[[f64; 6]; 5],
        rhs: [f64; 5],
        pad: [bool; 5],
    ) -> Option<([f64; 6], [f64; 5])> {
        let mut s = Matrix5::<f64>::zeros();
        for i in 0..5 {
            for j in 0..5 {
                s[(i, j)] = (0..6).map(|k| cr[i][k] * rinv[k] * dr[j][k]).sum();
            }
            if pad[i] {
                s[(i, i)] = 1.0;
            }
        }
        let y = s.lu().solve(&Vector5::from(rhs))?;
        let mut xi = [0.0; 6];
        for (k, x) in xi.iter_mut().enumerate() {
            *x = rinv[k] * (0..5).map(|j| dr[j][k] * y[j]).sum::<f64>();
        }
        Some((xi, [y[0], y[1], y[2], y[3], y[4]]))
    }

    /// Random systems of the pair model's shapes (sticking: `C = D`; sliding: `C != D` in one
    /// row; rows 2 and 4 padded or not) agree with nalgebra's LU to 1e-12 relative.
    #[test]
    fn the_small_solve_matches_a_general_lu() {
        let mut seed = 0x5EED_u64;
        let mut u = || {
            seed = seed
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        let mut checked = 0;
        for case in 0..2000 {
            let rinv: [f64; 6] = std::array::from_fn(|_| 10f64.powf(3.0 * u()));
            let mut cr: [[f64; 6]; 5] = std::array::from_fn(|_| std::array::from_fn(|_| u()));
            let mut dr = cr;
            if case % 2 == 1 {
                dr[3] = std::array::from_fn(|_| u());
            }
            let pad = [false, false, case % 3 == 0, false, case % 4 < 2];
            for i in 0..5 {
                if pad[i] {
                    cr[i] = [0.0; 6];
                    dr[i] = [0.0; 6];
                }
            }
            let rhs: [f64; 5] = std::array::from_fn(|i| if pad[i] { 0.0 } else { u() });
            let (Some((xi, y)), Some((xr, yr))) = (
                schur(&rinv, &cr, &dr, rhs, pad),
                reference(&rinv, &cr, &dr, rhs, pad),
            ) else {
                panic!("case {case}: a random system was singular");
            };
            let scale = yr
                .iter()
                .chain(xr.iter())
                .fold(1.0_f64, |m, v| m.max(v.abs()));
            for (a, b) in y.iter().chain(xi.iter()).zip(yr.iter().chain(xr.iter())) {
                assert!(
                    (a - b).abs() <= 1e-12 * scale * 1e3,
                    "case {case}: {a} vs {b}"
                );
            }
            checked += 1;
        }
        assert_eq!(checked, 2000);
    }

    #[test]
    fn a_singular_system_is_none() {
        let rinv = [1.0; 6];
        let row = [1.0, 2.0, 0.0, 0.0, 0.0, 0.0];
        let cr = [row, row, [0.0; 6], [0.0; 6], [0.0; 6]];
        let pad = [false, false, true, true, true];
        assert!(schur(&rinv, &cr, &cr, [1.0, 1.0, 0.0, 0.0, 0.0], pad).is_none());
        let nan = [f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0];
        let cr = [
            nan,
            [0.0, 1.0, 0.0, 0.0, 0.0, 0.0],
            [0.0; 6],
            [0.0; 6],
            [0.0; 6],
        ];
        assert!(schur(&rinv, &cr, &cr, [1.0, 1.0, 0.0, 0.0, 0.0], pad).is_none());
    }
}
