//! The table's Coulomb friction on one box, solved in the plane for one step.
//!
//! A box is a rigid body in the plane with twist `z = (v_x, v_y, omega)` and mass matrix
//! `M = diag(m, m, I_z)`; it rests on support points at offsets `r_i` from its centre of mass,
//! each carrying a normal impulse `P_i` over the step. Given the twist the rest of the step left
//! it with (`z_free`: the contacts, joints and gravity solved without the table's friction), the
//! step's friction is the one of maximal dissipation (implicit in the velocity, as a rigid-body
//! solver treats friction):
//!
//! `z+ = argmin_z  1/2 (z - z_free)^T M (z - z_free) + sum_i mu P_i |s_i(z)|`,
//! `s_i(z) = (v_x - omega r_iy, v_y + omega r_ix)` (the slip of point `i`).
//!
//! The objective is convex. At the minimiser a sliding point's friction impulse is
//! `-mu P_i s_i / |s_i|`: exactly opposed to its slip, whatever the box's shape and inertia. That
//! is the difference from rapier's per-contact solve, which caps the impulse that would stop a
//! point and so opposes its slip weighted by the point's effective mass (see the `world` module
//! docs). When the friction can absorb the box's momentum within the step (`M z_free` inside the
//! set of wrenches the supports can carry) the minimiser is `z+ = 0`: the box sticks.
//!
//! Solved by Newton's method on `|s| ~ sqrt(|s|^2 + eps^2)` with `eps` brought down from 1 mm/s
//! to 1e-9 m/s (each stage starts where the last ended; a backtracking line search keeps every
//! step descending). A sticking box is left creeping at about `eps`; a sliding one's friction
//! differs from the exact `mu P_i` by `eps^2 / (2 |s_i|^2)` of it. Nothing here allocates.

use nalgebra::{Matrix3, Vector3};

/// The smoothing stages, m/s of slip.
const EPS_STAGES_M_S: [f64; 4] = [1e-3, 1e-5, 1e-7, 1e-9];
/// Newton iterations per stage at most (a stage usually takes 2-8).
const MAX_NEWTON: usize = 60;

/// One box's data for [`solve`]. `offsets_m`, `limits_n_s` and `impulses_n_s` have one entry
/// per support point.
#[derive(Debug)]
pub(crate) struct PlanarBox<'a> {
    /// Mass, kg.
    pub mass_kg: f64,
    /// Moment of inertia about the vertical axis through the centre of mass, kg m^2.
    pub inertia_z_kg_m2: f64,
    /// Each support's horizontal offset from the centre of mass, world axes, m.
    pub offsets_m: &'a [[f64; 2]],
    /// Each support's largest friction impulse over the step, `mu P_i`, N s (>= 0).
    pub limits_n_s: &'a [f64],
}

/// A pusher pressing on the box: the step must leave the box's velocity at the contact point,
/// along the push direction, no slower than the pusher's (`a . z >= b`); while it presses, its
/// Coulomb friction acts in the horizontal plane along the face (`t`, normal to `n`), against
/// the box's slip on the pusher there (`a_t . z - b_t`), at most `limit_n_s`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct PusherConstraint {
    /// `(n_x, n_y, r_x n_y - r_y n_x)`: `n` the horizontal unit direction of the pusher's force
    /// on the box, `r` the contact point's offset from the centre of mass, m.
    pub a: [f64; 3],
    /// The pusher's velocity at the contact point along `n`, m/s.
    pub b: f64,
    /// `(t_x, t_y, r_x t_y - r_y t_x)` for the horizontal tangent `t = (-n_y, n_x)`.
    pub a_t: [f64; 3],
    /// The pusher's velocity at the contact point along `t`, m/s.
    pub b_t: f64,
    /// The largest friction impulse the pusher carries along `t` over the step, `mu_p P_n`
    /// (N s, >= 0; 0 for a frictionless pusher).
    pub limit_n_s: f64,
}

/// The pusher's friction as a term of the objective: `limit |a . z - b|`.
#[derive(Debug, Clone, Copy)]
struct Slide {
    a: Vector3<f64>,
    b: f64,
    limit: f64,
}

impl Slide {
    fn slip(&self, z: &Vector3<f64>) -> f64 {
        self.a.dot(z) - self.b
    }
}

/// What [`solve`] returns: the twist after the step's friction, and the pusher's friction
/// impulse on the box along its `t` (N s; 0 without a pressing pusher).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Solved {
    pub twist: [f64; 3],
    pub pusher_tangent_n_s: f64,
}

/// The twist after the step's friction, and each support's friction impulse (world axes, N s)
/// in `impulses_n_s`; with the pusher's friction impulse their sum and moment are
/// `M (z+ - z_free)`.
///
/// With a `pusher`, the twist at which the friction is taken is the one of maximal dissipation
/// among those the pusher's contact allows (`a . z >= b`): the friction of a pushed box is then
/// the one its constrained motion meets, whatever its inertia, and the pusher's normal impulse
/// (`M (z+ - z_free)` minus the friction's) is left to the caller's contact solver. While the
/// constraint binds, the pusher's own friction is part of the same minimisation (the term
/// `limit_n_s |a_t . z - b_t|`): its impulse opposes the box's slip along the face at its
/// limit, or holds the box's contact point to the pusher's (sticking) below it. Without it,
/// friction taken at the unconstrained twist decelerates the box before the push restores it
/// along the contact normal only, and that biases its turn by `I_z` (a 4 cm box at friction 0.2,
/// pushed 7 mm off centre, turned 83.3 degrees in 5 cm, and 86.4 with a quarter of its inertia).
///
/// Returns `z_free` unchanged (and zero impulses) when no support carries load, when the mass
/// or inertia is not positive and finite, or when an input is not finite.
pub(crate) fn solve(
    b: &PlanarBox<'_>,
    z_free: [f64; 3],
    pusher: Option<&PusherConstraint>,
    impulses_n_s: &mut [[f64; 2]],
) -> Solved {
    let n = b
        .offsets_m
        .len()
        .min(b.limits_n_s.len())
        .min(impulses_n_s.len());
    for imp in impulses_n_s.iter_mut() {
        *imp = [0.0, 0.0];
    }
    let usable = b.mass_kg.is_finite()
        && b.mass_kg > 0.0
        && b.inertia_z_kg_m2.is_finite()
        && b.inertia_z_kg_m2 > 0.0
        && z_free.iter().all(|v| v.is_finite())
        && b.offsets_m[..n]
            .iter()
            .all(|r| r[0].is_finite() && r[1].is_finite())
        && b.limits_n_s[..n].iter().all(|c| c.is_finite() && *c >= 0.0);
    let unchanged = Solved {
        twist: z_free,
        pusher_tangent_n_s: 0.0,
    };
    if !usable || b.limits_n_s[..n].iter().all(|c| *c == 0.0) {
        return unchanged;
    }
    let m = Vector3::new(b.mass_kg, b.mass_kg, b.inertia_z_kg_m2);
    // Length that makes omega comparable with a speed in the step test.
    let radius = (b.inertia_z_kg_m2 / b.mass_kg).sqrt();
    let zf = Vector3::from(z_free);
    let mut z = minimise(b, n, &m, &zf, zf, None, None, radius);
    let mut slide = None;
    let finite = |p: &&PusherConstraint| {
        p.a.iter()
            .chain(&p.a_t)
            .chain([&p.b, &p.b_t, &p.limit_n_s])
            .all(|v| v.is_finite())
            && p.limit_n_s >= 0.0
    };
    if let Some(p) = pusher.filter(finite) {
        let a = Vector3::from(p.a);
        // A pusher only pushes: the constraint binds when the free minimiser is slower than
        // it. Then start on the plane `a . z = b` (the free one moved onto it in the metric
        // `M`) and minimise within it, with the pusher's friction.
        let minv_a = a.component_div(&m);
        let q = a.dot(&minv_a);
        if a.dot(&z) < p.b && q.is_finite() && q > 0.0 {
            let on_plane = z + minv_a * ((p.b - a.dot(&z)) / q);
            slide = (p.limit_n_s > 0.0).then(|| Slide {
                a: Vector3::from(p.a_t),
                b: p.b_t,
                limit: p.limit_n_s,
            });
            z = minimise(b, n, &m, &zf, on_plane, Some(&a), slide.as_ref(), radius);
        }
    }
    let eps = EPS_STAGES_M_S[EPS_STAGES_M_S.len() - 1];
    // The twist the impulses give exactly (the minimiser's optimality condition up to the
    // solver's tolerance), so the caller's body and this answer agree.
    let mut out = zf;
    for ((imp, &r), &c) in impulses_n_s
        .iter_mut()
        .zip(b.offsets_m)
        .zip(b.limits_n_s)
        .take(n)
    {
        let s = slip(r, &z);
        let rho = (s[0] * s[0] + s[1] * s[1] + eps * eps).sqrt();
        let [px, py] = [-c * s[0] / rho, -c * s[1] / rho];
        *imp = [px, py];
        out[0] += px / m[0];
        out[1] += py / m[1];
        out[2] += (r[0] * py - r[1] * px) / m[2];
    }
    let mut pusher_tangent_n_s = 0.0;
    if let Some(sl) = &slide {
        let s = sl.slip(&z);
        pusher_tangent_n_s = -sl.limit * s / (s * s + eps * eps).sqrt();
        out += sl.a.component_div(&m) * pusher_tangent_n_s;
    }
    Solved {
        twist: [out[0], out[1], out[2]],
        pusher_tangent_n_s,
    }
}

/// Newton's method on the smoothed objective (with the pusher's `slide` term if any) from `z`,
/// through the smoothing stages; with a `plane` normal `a`, within the plane through `z` (each
/// step `d` solves the quadratic model with `a . d = 0`, so a start on `a . z = b` stays on it).
#[allow(clippy::too_many_arguments)]
fn minimise(
    b: &PlanarBox<'_>,
    n: usize,
    m: &Vector3<f64>,
    zf: &Vector3<f64>,
    mut z: Vector3<f64>,
    plane: Option<&Vector3<f64>>,
    slide: Option<&Slide>,
    radius: f64,
) -> Vector3<f64> {
    for eps in EPS_STAGES_M_S {
        // The objective at `z` once computed (by the accepted trial of the step before).
        let mut f_z = None;
        for _ in 0..MAX_NEWTON {
            let (g, h) = gradient_hessian(b, n, m, zf, &z, slide, eps);
            let Some(chol) = h.cholesky() else {
                break;
            };
            let u = chol.solve(&g);
            let d = match plane {
                None => -u,
                Some(a) => {
                    let w = chol.solve(a);
                    let aw = a.dot(&w);
                    if !(aw.is_finite() && aw > 0.0) {
                        break;
                    }
                    -(u + w * (-a.dot(&u) / aw))
                }
            };
            let slope = g.dot(&d);
            if slope.is_nan() || slope >= 0.0 {
                break;
            }
            if !descend(b, n, m, zf, &mut z, &mut f_z, &d, slope, slide, eps, radius) {
                break;
            }
        }
    }
    z
}

/// One backtracking (Armijo) step from `z` along the descent direction `d` (`slope` the
/// directional derivative, negative): `z` moves to the first of `d, d/2, d/4, ...` that lowers
/// the objective enough. `f_z` is the objective at `z` (computed here if `None`), and at the
/// new `z` on success. `false` when none does or the step was below `1e-3 eps` (converged at this
/// smoothing), which ends the stage.
#[allow(clippy::too_many_arguments)]
fn descend(
    b: &PlanarBox<'_>,
    n: usize,
    m: &Vector3<f64>,
    zf: &Vector3<f64>,
    z: &mut Vector3<f64>,
    f_z: &mut Option<f64>,
    d: &Vector3<f64>,
    slope: f64,
    slide: Option<&Slide>,
    eps: f64,
    radius: f64,
) -> bool {
    let f0 = *f_z.get_or_insert_with(|| objective(b, n, m, zf, z, slide, eps));
    let mut t = 1.0;
    for _ in 0..60 {
        let trial = *z + d * t;
        let f_trial = objective(b, n, m, zf, &trial, slide, eps);
        if f_trial <= f0 + 1e-4 * t * slope {
            *z = trial;
            *f_z = Some(f_trial);
            let step = (d[0].abs().max(d[1].abs()).max(d[2].abs() * radius)) * t;
            return step >= 1e-3 * eps;
        }
        t *= 0.5;
    }
    false
}

fn slip(r: [f64; 2], z: &Vector3<f64>) -> [f64; 2] {
    [z[0] - z[2] * r[1], z[1] + z[2] * r[0]]
}

fn objective(
    b: &PlanarBox<'_>,
    n: usize,
    m: &Vector3<f64>,
    zf: &Vector3<f64>,
    z: &Vector3<f64>,
    slide: Option<&Slide>,
    eps: f64,
) -> f64 {
    let dz = z - zf;
    let mut f = 0.5 * (m[0] * dz[0] * dz[0] + m[1] * dz[1] * dz[1] + m[2] * dz[2] * dz[2]);
    for i in 0..n {
        let s = slip(b.offsets_m[i], z);
        f += b.limits_n_s[i] * ((s[0] * s[0] + s[1] * s[1] + eps * eps).sqrt() - eps);
    }
    if let Some(sl) = slide {
        let s = sl.slip(z);
        f += sl.limit * ((s * s + eps * eps).sqrt() - eps);
    }
    f
}

fn gradient_hessian(
    b: &PlanarBox<'_>,
    n: usize,
    m: &Vector3<f64>,
    zf: &Vector3<f64>,
    z: &Vector3<f64>,
    slide: Option<&Slide>,
    eps: f64,
) -> (Vector3<f64>, Matrix3<f64>) {
    let dz = z - zf;
    let mut g = m.component_mul(&dz);
    let mut h = Matrix3::from_diagonal(m);
    for i in 0..n {
        let c = b.limits_n_s[i];
        if c == 0.0 {
            continue;
        }
        let [rx, ry] = b.offsets_m[i];
        let s = slip(b.offsets_m[i], z);
        let rho2 = s[0] * s[0] + s[1] * s[1] + eps * eps;
        let rho = rho2.sqrt();
        // J = [[1, 0, -ry], [0, 1, rx]].
        let u = [s[0] / rho, s[1] / rho];
        g[0] += c * u[0];
        g[1] += c * u[1];
        g[2] += c * (-ry * u[0] + rx * u[1]);
        // K = (I - u u^T) / rho, then J^T K J.
        let k00 = (1.0 - u[0] * u[0]) / rho;
        let k01 = -u[0] * u[1] / rho;
        let k11 = (1.0 - u[1] * u[1]) / rho;
        let a = [[1.0, 0.0], [0.0, 1.0], [-ry, rx]];
        for p in 0..3 {
            for q in 0..3 {
                let kp0 = k00 * a[q][0] + k01 * a[q][1];
                let kp1 = k01 * a[q][0] + k11 * a[q][1];
                h[(p, q)] += c * (a[p][0] * kp0 + a[p][1] * kp1);
            }
        }
    }
    if let Some(sl) = slide {
        // d/dz of limit sqrt(s^2 + eps^2) with s = a . z - b: limit s / rho a, and the
        // curvature limit eps^2 / rho^3 a a^T.
        let s = sl.slip(z);
        let rho = (s * s + eps * eps).sqrt();
        g += sl.a * (sl.limit * s / rho);
        h += sl.a * sl.a.transpose() * (sl.limit * eps * eps / (rho * rho * rho));
    }
    (g, h)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 4 x 4 grid on a `l x w` footprint, each point carrying `p` N s.
    fn grid(l: f64, w: f64, p: f64) -> (Vec<[f64; 2]>, Vec<f64>) {
        let mut r = Vec::new();
        for ix in 0..4 {
            for iy in 0..4 {
                r.push([
                    ((ix as f64 + 0.5) / 4.0 - 0.5) * l,
                    ((iy as f64 + 0.5) / 4.0 - 0.5) * w,
                ]);
            }
        }
        let n = r.len();
        (r, vec![p; n])
    }

    fn inertia(m: f64, l: f64, w: f64) -> f64 {
        m * (l * l + w * w) / 12.0
    }

    /// A 0.4 kg, 4 x 4 cm box on a 4 x 4 grid whose limits are ten times what stops it from
    /// 2 cm/s within the step: mass, size, each support's limit, offsets, limits.
    fn stopped_in_a_step() -> (f64, [f64; 2], f64, Vec<[f64; 2]>, Vec<f64>) {
        let (m, size) = (0.4, [0.04, 0.04]);
        let p = 10.0 * m * 0.02 / 16.0;
        let (r, c) = grid(size[0], size[1], p);
        (m, size, p, r, c)
    }

    /// A solid `m` kg box of footprint `size` on supports `r` with limits `c`.
    fn planar_box<'a>(m: f64, size: [f64; 2], r: &'a [[f64; 2]], c: &'a [f64]) -> PlanarBox<'a> {
        PlanarBox {
            mass_kg: m,
            inertia_z_kg_m2: inertia(m, size[0], size[1]),
            offsets_m: r,
            limits_n_s: c,
        }
    }

    /// Twist, impulses, offsets, each support's limit.
    type GridStep = ([f64; 3], Vec<[f64; 2]>, Vec<[f64; 2]>, f64);

    /// Solves the step of a `l x w`, `m` kg box on a 4 x 4 grid, each support limited to
    /// `mu m g dt / 16`; returns the twist, the impulses, the offsets and the limits.
    fn solve_grid(m: f64, size: [f64; 2], mu: f64, z_free: [f64; 3]) -> GridStep {
        let (dt, g) = (1e-3, 9.81);
        let p = mu * m * g * dt / 16.0;
        let (r, c) = grid(size[0], size[1], p);
        let b = planar_box(m, size, &r, &c);
        let mut imp = vec![[0.0; 2]; 16];
        let z = solve(&b, z_free, None, &mut imp).twist;
        (z, imp, r, p)
    }

    /// The exact (unsmoothed) objective, for checking the minimiser from outside.
    fn exact_objective(b: &PlanarBox<'_>, zf: [f64; 3], z: [f64; 3]) -> f64 {
        let m = [b.mass_kg, b.mass_kg, b.inertia_z_kg_m2];
        let mut f = 0.0;
        for k in 0..3 {
            f += 0.5 * m[k] * (z[k] - zf[k]).powi(2);
        }
        for (r, c) in b.offsets_m.iter().zip(b.limits_n_s) {
            let s = [z[0] - z[2] * r[1], z[1] + z[2] * r[0]];
            f += c * s[0].hypot(s[1]);
        }
        f
    }

    #[test]
    fn a_sliding_box_loses_mu_g_dt_of_speed_along_its_slide() {
        // 0.4 kg at mu 0.5 over 1 ms: friction impulse mu m g dt = 1.962e-3 N s in all.
        let (mu, dt, g) = (0.5, 1e-3, 9.81);
        let v = [0.3, -0.4];
        let (z, _, _, _) = solve_grid(0.4, [0.12, 0.05], mu, [v[0], v[1], 0.0]);
        let speed = v[0].hypot(v[1]);
        let expect = speed - mu * g * dt;
        assert!((z[0].hypot(z[1]) - expect).abs() < 1e-12, "{z:?}");
        assert!(
            (z[0] * v[1] - z[1] * v[0]).abs() < 1e-12,
            "direction kept: {z:?}"
        );
        assert!(z[2].abs() < 1e-12, "a symmetric grid adds no turn: {z:?}");
    }

    #[test]
    fn a_spinning_box_loses_the_supports_moment_over_its_inertia() {
        let (m, l, w) = (0.4, 0.08, 0.06);
        let (z, imp, r, p) = solve_grid(m, [l, w], 0.8, [0.0, 0.0, 3.0]);
        let i_z = inertia(m, l, w);
        let moment: f64 = r.iter().map(|q| p * q[0].hypot(q[1])).sum();
        assert!((z[2] - (3.0 - moment / i_z)).abs() < 1e-10, "{z:?}");
        assert!(z[0].abs() < 1e-12 && z[1].abs() < 1e-12, "{z:?}");
        // Each point's impulse is tangential: normal to its offset, magnitude mu P.
        for (q, f) in r.iter().zip(&imp) {
            assert!((f[0].hypot(f[1]) - p).abs() < 1e-15);
            assert!((f[0] * q[0] + f[1] * q[1]).abs() < 1e-15);
        }
    }

    #[test]
    fn momentum_the_supports_can_absorb_leaves_the_box_at_rest() {
        let (m, mu, dt, g) = (0.4, 0.3, 1e-3, 9.81);
        // 90 % of what the friction can stop in translation, plus a little turn.
        let v = 0.9 * mu * g * dt;
        let (z, imp, _, _) = solve_grid(m, [0.12, 0.05], mu, [v, 0.0, 0.01]);
        // Creeping at about the smoothing's 1e-9 m/s at the supports.
        assert!(
            z[0].hypot(z[1]) < 1e-8 && (z[2] * 0.13).abs() < 1e-8,
            "{z:?}"
        );
        let total: f64 = imp.iter().map(|f| f[0]).sum();
        assert!((total + m * v).abs() < 1e-8 * m, "{total}");
    }

    #[test]
    fn slide_and_turn_matches_a_brute_force_minimum_and_opposes_each_slip() {
        let (m, dt, g) = (0.4, 1e-3, 9.81);
        let mut rng = 0x9e37_79b9_7f4a_7c15_u64;
        let mut next = || {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            (rng >> 11) as f64 / (1u64 << 53) as f64
        };
        for case in 0..40 {
            let l = 0.04 + 0.08 * next();
            let w = 0.04 + 0.08 * next();
            let mu = 0.2 + 0.6 * next();
            // Uneven loads (a tipping moment shifts them forward).
            let (r, mut c) = grid(l, w, 0.0);
            for (k, ck) in c.iter_mut().enumerate() {
                *ck = mu * m * g * dt / 16.0 * (0.5 + next() + 0.02 * k as f64);
            }
            let b = PlanarBox {
                mass_kg: m,
                inertia_z_kg_m2: inertia(m, l, w),
                offsets_m: &r,
                limits_n_s: &c,
            };
            let zf = [
                0.05 * (next() - 0.5),
                0.05 * (next() - 0.5),
                1.5 * (next() - 0.5),
            ];
            let mut imp = vec![[0.0; 2]; 16];
            let z = solve(&b, zf, None, &mut imp).twist;
            let f = exact_objective(&b, zf, z);
            // No nearby twist does better (the objective is convex: a local check is global).
            for k in 0..200 {
                let scale = 1e-6 * (1.0 + (k % 4) as f64 * 30.0);
                let trial = [
                    z[0] + scale * (next() - 0.5),
                    z[1] + scale * (next() - 0.5),
                    z[2] + scale * 20.0 * (next() - 0.5),
                ];
                assert!(
                    exact_objective(&b, zf, trial) >= f - 1e-15,
                    "case {case}: {trial:?} beats {z:?}"
                );
            }
            // Sliding points: impulse mu P against the slip.
            for i in 0..16 {
                let s = [z[0] - z[2] * r[i][1], z[1] + z[2] * r[i][0]];
                let sn = s[0].hypot(s[1]);
                if sn > 1e-6 {
                    let fi = imp[i];
                    assert!(
                        (fi[0].hypot(fi[1]) - c[i]).abs() < 1e-6 * c[i],
                        "case {case}"
                    );
                    let cross = fi[0] * s[1] - fi[1] * s[0];
                    let dot = fi[0] * s[0] + fi[1] * s[1];
                    assert!(
                        cross.abs() < 1e-6 * c[i] * sn && dot < 0.0,
                        "case {case}: {cross} {dot} {sn} {z:?} {zf:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn no_load_or_bad_numbers_leave_the_twist_alone() {
        let (r, c) = grid(0.1, 0.1, 0.0);
        let b = PlanarBox {
            mass_kg: 0.4,
            inertia_z_kg_m2: 1e-3,
            offsets_m: &r,
            limits_n_s: &c,
        };
        let mut imp = vec![[1.0; 2]; 16];
        assert_eq!(
            solve(&b, [0.1, 0.2, 0.3], None, &mut imp).twist,
            [0.1, 0.2, 0.3]
        );
        assert!(imp.iter().all(|f| *f == [0.0, 0.0]));
        let (r, c) = grid(0.1, 0.1, 1e-4);
        let b = PlanarBox {
            mass_kg: f64::NAN,
            inertia_z_kg_m2: 1e-3,
            offsets_m: &r,
            limits_n_s: &c,
        };
        assert_eq!(
            solve(&b, [0.1, 0.2, 0.3], None, &mut imp).twist,
            [0.1, 0.2, 0.3]
        );
        let b = PlanarBox {
            mass_kg: 0.4,
            inertia_z_kg_m2: 1e-3,
            offsets_m: &r,
            limits_n_s: &c,
        };
        assert_eq!(
            solve(&b, [f64::INFINITY, 0.2, 0.3], None, &mut imp).twist[0],
            f64::INFINITY
        );
    }

    /// A box the friction alone would stop within the step, pushed at its middle by a pusher
    /// moving at its speed: without the pusher the box sticks (its friction takes its whole
    /// momentum), with it the box keeps the pusher's speed, so every support slides and carries
    /// its whole limit against the push, and nothing turns. Pushed 15 mm off centre instead,
    /// the supports' friction turns against the moment the push would give.
    #[test]
    fn a_pushed_box_takes_the_friction_of_the_motion_the_pusher_allows() {
        let (m, size, p, r, c) = stopped_in_a_step();
        let b = planar_box(m, size, &r, &c);
        let z_free = [0.02, 0.0, 0.0];
        let mut imp = vec![[0.0; 2]; 16];
        let free = solve(&b, z_free, None, &mut imp).twist;
        assert!(free.iter().all(|v| v.abs() < 1e-6), "{free:?}");
        let push = PusherConstraint {
            a: [1.0, 0.0, 0.0],
            b: 0.02,
            a_t: [0.0, 1.0, -0.02],
            b_t: 0.0,
            limit_n_s: 0.0,
        };
        solve(&b, z_free, Some(&push), &mut imp);
        for f in &imp {
            assert!(
                (f[0] + p).abs() < 1e-9 * p && f[1].abs() < 1e-9 * p,
                "{f:?}"
            );
        }
        // Off centre: the contact at (-20, 15) mm, pushing along +x.
        let push = PusherConstraint {
            a: [1.0, 0.0, -0.015],
            b: 0.02,
            a_t: [0.0, 1.0, -0.02],
            b_t: 0.0,
            limit_n_s: 0.0,
        };
        solve(&b, z_free, Some(&push), &mut imp);
        let moment: f64 = imp
            .iter()
            .zip(&r)
            .map(|(f, r)| r[0] * f[1] - r[1] * f[0])
            .sum();
        let total: f64 = imp.iter().map(|f| f[0].hypot(f[1])).sum();
        // The push at +15 mm turns the box clockwise; its friction's moment is
        // counter-clockwise, and a sticking support carries less than its limit.
        assert!(moment > 0.0, "{moment}");
        assert!(total <= 16.0 * p * (1.0 + 1e-9));
    }

    /// The pusher's friction along the face (Coulomb's law at the pusher): the box pushed at
    /// its middle by a pusher that also moves along the face at 1 cm/s. With a small limit the
    /// pusher slides on the box and its friction is the whole limit, against the box's slip
    /// relative to it; with a large one the contact sticks (the box's contact point keeps the
    /// pusher's tangential speed) and the friction is below the limit.
    #[test]
    fn the_pushers_friction_opposes_its_slip_at_its_limit_or_holds_the_contact() {
        let (m, size, p, r, c) = stopped_in_a_step();
        let b = planar_box(m, size, &r, &c);
        let z_free = [0.02, 0.0, 0.0];
        let mut imp = vec![[0.0; 2]; 16];
        // Contact at (-20, 0) mm pushing +x; t = (0, 1), so a_t = (0, 1, r_x) = (0, 1, -0.02).
        let push = |limit| PusherConstraint {
            a: [1.0, 0.0, 0.0],
            b: 0.02,
            a_t: [0.0, 1.0, -0.02],
            b_t: 0.01,
            limit_n_s: limit,
        };
        let small = 0.01 * p;
        let sol = solve(&b, z_free, Some(&push(small)), &mut imp);
        let z = sol.twist;
        let slip = z[1] - 0.02 * z[2] - 0.01;
        assert!(
            slip < -1e-6,
            "the box lags the pusher along the face: {slip}"
        );
        assert!(
            (sol.pusher_tangent_n_s - small).abs() < 1e-9 * small,
            "{} against {small}",
            sol.pusher_tangent_n_s
        );
        // Momentum: the supports' and the pusher's friction account for M (z+ - z_free) but
        // for the pusher's normal impulse (along x only).
        let fy: f64 = imp.iter().map(|f| f[1]).sum::<f64>() + sol.pusher_tangent_n_s;
        assert!((m * (z[1] - z_free[1]) - fy).abs() < 1e-12, "{fy}");
        let big = 100.0 * p;
        let sol = solve(&b, z_free, Some(&push(big)), &mut imp);
        let z = sol.twist;
        let slip = z[1] - 0.02 * z[2] - 0.01;
        assert!(slip.abs() < 1e-7, "sticking: {slip}");
        assert!(
            sol.pusher_tangent_n_s > 0.0 && sol.pusher_tangent_n_s < big,
            "{}",
            sol.pusher_tangent_n_s
        );
        // A frictionless pusher (limit 0) adds nothing.
        let sol = solve(&b, z_free, Some(&push(0.0)), &mut imp);
        assert_eq!(sol.pusher_tangent_n_s, 0.0);
    }
}
