//! Coulomb friction on a sliding box (paper section III-A) and the quasi-static push it implies.
//!
//! A contact element at body point `r = (x, y)` moving at `v(r) = (v_x - w y, v_y + w x)` feels
//! `-mu p(r) v / |v|`; the load on the box is that integrated over the patch (the three integrals
//! of the notes' section III-A). For a uniform pressure on a rectangle the integrals have closed
//! forms about the centre of rotation `(x_c, y_c) = (-v_y / w, v_x / w)`: with `X = x - x_c`,
//! `Y = y - y_c`, `r = sqrt(X^2 + Y^2)` the unit velocity is `sign(w) (-Y, X) / r`, and
//!
//! ```text
//! F_x =  mu p s I_Y,   F_y = -mu p s I_X,   M = -mu p s (I_R + x_c I_X + y_c I_Y),   s = sign(w)
//! I_X = [[ (Y r + X^2 ln(Y + r)) / 2 ]],      I_Y = [[ (X r + Y^2 ln(X + r)) / 2 ]]
//! I_R = [[ (2 X Y r + X^3 ln(Y + r) + Y^3 ln(X + r)) / 6 ]]
//! ```
//!
//! where `[[P]]` is `P` summed over the rectangle's corners with signs `+ - - +`. The centre of
//! rotation inside the patch is an integrable singularity: the primitives are continuous there
//! (`X^2 ln(Y + r) -> 0` as `X -> 0`), and `ln(Y + r)` is evaluated as `ln(X^2 / (r - Y))` for
//! `Y < 0` so no term is `0 * inf`. Far from the patch (centre of rotation beyond
//! [`FAR_FIELD_RATIO`] half-diagonals, including pure translation) the corner sums cancel badly,
//! and the integrand is smooth there, so a 6 x 6 Gauss-Legendre rule is used instead (error below
//! 1e-12 relative, see the tests).
//!
//! Pressure may also be given as weighted support points, e.g. the simulator's 4 x 4 grid
//! (`slp_sim::Sim::support_points_body`), so the model sees exactly the simulator's contacts.

use crate::error::{PlannerError, finite};
use crate::push::{Contact, ContactMode, ContactSolution, QuasiStatic, Twist, Wrench};

/// Centre-of-rotation distance, in half-diagonals of the patch, beyond which the uniform patch
/// uses Gauss-Legendre quadrature instead of the closed form (whose corner sums lose about
/// `(ratio)^3` ulps to cancellation).
pub const FAR_FIELD_RATIO: f64 = 12.0;

const GL6_X: [f64; 6] = [
    -0.932_469_514_203_152,
    -0.661_209_386_466_264_5,
    -0.238_619_186_083_196_9,
    0.238_619_186_083_196_9,
    0.661_209_386_466_264_5,
    0.932_469_514_203_152,
];
const GL6_W: [f64; 6] = [
    0.171_324_492_379_170_3,
    0.360_761_573_048_138_6,
    0.467_913_934_572_691,
    0.467_913_934_572_691,
    0.360_761_573_048_138_6,
    0.171_324_492_379_170_3,
];

/// A support point of a box: body-axes position and its share of the normal load.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SupportPoint {
    /// Body x, metres.
    pub x_m: f64,
    /// Body y, metres.
    pub y_m: f64,
    /// Relative weight (any positive scale: weights are normalised to sum to one).
    pub weight: f64,
}

/// How the normal load is spread over the box's bottom.
#[derive(Debug, Clone, PartialEq)]
enum Pressure {
    /// Uniform over `[-a, a] x [-b, b]`.
    Uniform { a: f64, b: f64 },
    /// Weighted points, weights summing to one.
    Points(Vec<SupportPoint>),
}

/// How a box's weight is spread over its footprint.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Layout {
    /// Uniform pressure over the footprint (closed form).
    Uniform,
    /// The simulator's `n x n` grid of equal support points.
    Grid(usize),
}

/// A box's friction patch on the table: the pressure distribution, the box-table friction
/// coefficient and the normal load.
#[derive(Debug, Clone, PartialEq)]
pub struct CoulombPatch {
    pressure: Pressure,
    mu: f64,
    normal_load_n: f64,
    /// Half-diagonal of the patch's bounding box: the length scale of the solves.
    half_diag_m: f64,
}

fn check_mu_load(mu: f64, normal_load_n: f64) -> Result<(), PlannerError> {
    finite(mu, "friction coefficient")?;
    finite(normal_load_n, "normal load")?;
    if mu <= 0.0 {
        return Err(PlannerError::BadParameter {
            name: "mu",
            value: mu,
            expected: "> 0",
        });
    }
    if normal_load_n <= 0.0 {
        return Err(PlannerError::BadParameter {
            name: "normal_load_n",
            value: normal_load_n,
            expected: "> 0",
        });
    }
    Ok(())
}

impl CoulombPatch {
    /// A uniform pressure over a `length_m x width_m` rectangle centred on the body origin.
    ///
    /// # Errors
    /// Non-finite inputs, a non-positive size, friction or load.
    pub fn uniform(
        length_m: f64,
        width_m: f64,
        mu: f64,
        normal_load_n: f64,
    ) -> Result<Self, PlannerError> {
        crate::push::BoxSize::new(length_m, width_m).check()?;
        check_mu_load(mu, normal_load_n)?;
        let (a, b) = (0.5 * length_m, 0.5 * width_m);
        Ok(Self {
            pressure: Pressure::Uniform { a, b },
            mu,
            normal_load_n,
            half_diag_m: a.hypot(b),
        })
    }

    /// The load carried by weighted support points.
    ///
    /// # Errors
    /// No points, a non-finite coordinate, a negative or all-zero weight, bad friction or load.
    pub fn from_points(
        points: &[SupportPoint],
        mu: f64,
        normal_load_n: f64,
    ) -> Result<Self, PlannerError> {
        check_mu_load(mu, normal_load_n)?;
        let mut total = 0.0;
        let mut reach: f64 = 0.0;
        for p in points {
            finite(p.x_m, "support point x")?;
            finite(p.y_m, "support point y")?;
            finite(p.weight, "support point weight")?;
            if p.weight < 0.0 {
                return Err(PlannerError::BadParameter {
                    name: "support point weight",
                    value: p.weight,
                    expected: ">= 0",
                });
            }
            total += p.weight;
            reach = reach.max(p.x_m.hypot(p.y_m));
        }
        if !(total > 0.0 && total.is_finite()) {
            return Err(PlannerError::BadParameter {
                name: "total support weight",
                value: total,
                expected: "> 0 and finite",
            });
        }
        let pts = points
            .iter()
            .map(|p| SupportPoint {
                weight: p.weight / total,
                ..*p
            })
            .collect();
        Ok(Self {
            pressure: Pressure::Points(pts),
            mu,
            normal_load_n,
            half_diag_m: reach.max(1e-9),
        })
    }

    /// Equal weights on the given body points, e.g. `slp_sim::Sim::support_points_body(i)`.
    ///
    /// # Errors
    /// As [`CoulombPatch::from_points`].
    pub fn equal_points(
        points_m: &[[f64; 2]],
        mu: f64,
        normal_load_n: f64,
    ) -> Result<Self, PlannerError> {
        let pts: Vec<SupportPoint> = points_m
            .iter()
            .map(|p| SupportPoint {
                x_m: p[0],
                y_m: p[1],
                weight: 1.0,
            })
            .collect();
        Self::from_points(&pts, mu, normal_load_n)
    }

    /// The simulator's layout: the centres of `n x n` equal cells of the footprint, equal weights
    /// (`slp_sim`'s support grid; `n = 4` by default).
    ///
    /// # Errors
    /// As [`CoulombPatch::uniform`], and `n == 0`.
    pub fn grid(
        length_m: f64,
        width_m: f64,
        n: usize,
        mu: f64,
        normal_load_n: f64,
    ) -> Result<Self, PlannerError> {
        crate::push::BoxSize::new(length_m, width_m).check()?;
        if n == 0 {
            return Err(PlannerError::BadParameter {
                name: "grid n",
                value: 0.0,
                expected: ">= 1",
            });
        }
        let mut pts = Vec::with_capacity(n * n);
        for i in 0..n {
            for j in 0..n {
                pts.push(SupportPoint {
                    x_m: length_m * ((i as f64 + 0.5) / n as f64 - 0.5),
                    y_m: width_m * ((j as f64 + 0.5) / n as f64 - 0.5),
                    weight: 1.0,
                });
            }
        }
        Self::from_points(&pts, mu, normal_load_n)
    }

    /// The patch of a `length_m x width_m` box with the given layout.
    ///
    /// # Errors
    /// As [`CoulombPatch::uniform`] and [`CoulombPatch::grid`].
    pub fn with_layout(
        length_m: f64,
        width_m: f64,
        layout: Layout,
        mu: f64,
        normal_load_n: f64,
    ) -> Result<Self, PlannerError> {
        match layout {
            Layout::Uniform => Self::uniform(length_m, width_m, mu, normal_load_n),
            Layout::Grid(n) => Self::grid(length_m, width_m, n, mu, normal_load_n),
        }
    }

    /// Box-table friction coefficient.
    #[must_use]
    pub fn mu(&self) -> f64 {
        self.mu
    }

    /// Normal load, N.
    #[must_use]
    pub fn normal_load_n(&self) -> f64 {
        self.normal_load_n
    }

    /// The mean distance of the pressure from the body origin, metres: the frictional moment of
    /// a pure rotation about the origin is `mu N` times this.
    #[must_use]
    pub fn mean_radius_m(&self) -> f64 {
        match &self.pressure {
            Pressure::Uniform { a, b } => rect_integrals(-a, *a, -b, *b).2 / (4.0 * a * b),
            Pressure::Points(pts) => pts.iter().map(|p| p.weight * p.x_m.hypot(p.y_m)).sum(),
        }
    }

    /// The viscous model's `c` that this patch is equivalent to: `c = M_max / F_max` (the
    /// ellipsoidal fit of the limit surface through its pure-translation and pure-rotation
    /// points), i.e. [`CoulombPatch::mean_radius_m`]. An ellipsoidal limit surface
    /// `(F/F_max)^2 + (M/M_max)^2 = 1` gives `w / v = u F_max^2 / M_max^2` for a normal push at
    /// lever arm `u`, and the viscous model gives `w / v = u / c^2` (notes, position control).
    #[must_use]
    pub fn equivalent_c_m(&self) -> f64 {
        self.mean_radius_m()
    }

    /// The `c` of the viscous model that predicts a frictionless normal push at `offset_m` on
    /// `edge` exactly: `c^2 = u v / w` from this patch's quasi-static solve (the notes'
    /// position-controlled form solved for `c`). A Coulomb box has no single `c`: for a uniform
    /// square it runs from about 0.76 (offset -> 0) to 1.07 (offset at the corner) times
    /// [`CoulombPatch::equivalent_c_m`]. An offset below 1e-3 of the half edge is evaluated at
    /// that value (the `u -> 0` limit).
    ///
    /// # Errors
    /// An offset beyond the edge, non-finite inputs, a failed solve.
    pub fn equivalent_c_at(
        &self,
        size: crate::push::BoxSize,
        edge: crate::push::Edge,
        offset_m: f64,
    ) -> Result<f64, PlannerError> {
        equivalent_c_of(self, size, edge, offset_m)
    }

    /// The friction load on the box for a body twist: force and moment about the body origin,
    /// body axes. A twist of zero gives a zero load (static friction is set-valued; zero is the
    /// least-norm member). Homogeneous of degree 0 in the twist.
    ///
    /// # Errors
    /// [`PlannerError::NotFinite`] for a non-finite twist.
    ///
    /// # Real-time
    /// A uniform patch allocates nothing: 4 square roots and 8 logarithms (or 36 square roots in
    /// the far field).
    pub fn friction(&self, twist: &Twist) -> Result<Wrench, PlannerError> {
        finite(twist.vx_m_s, "twist vx")?;
        finite(twist.vy_m_s, "twist vy")?;
        finite(twist.w_rad_s, "twist w")?;
        Ok(self.friction_unchecked(twist))
    }

    fn friction_unchecked(&self, tw: &Twist) -> Wrench {
        let mu_n = self.mu * self.normal_load_n;
        match &self.pressure {
            Pressure::Points(pts) => {
                let mut out = Wrench::default();
                let scale = tw.vx_m_s.abs() + tw.vy_m_s.abs() + tw.w_rad_s.abs() * self.half_diag_m;
                for p in pts {
                    let v = tw.point_velocity([p.x_m, p.y_m]);
                    let s = (v[0] * v[0] + v[1] * v[1]).sqrt();
                    // A point at the centre of rotation does not slide: its friction is
                    // indeterminate within the cone, and zero is the least-norm choice.
                    if s <= 1e-14 * scale || s == 0.0 {
                        continue;
                    }
                    let k = -mu_n * p.weight / s;
                    let (fx, fy) = (k * v[0], k * v[1]);
                    out.fx_n += fx;
                    out.fy_n += fy;
                    out.m_nm += p.x_m * fy - p.y_m * fx;
                }
                out
            }
            Pressure::Uniform { a, b } => {
                let (a, b) = (*a, *b);
                let v = tw.vx_m_s.hypot(tw.vy_m_s);
                let w = tw.w_rad_s;
                if v == 0.0 && w == 0.0 {
                    return Wrench::default();
                }
                if v >= FAR_FIELD_RATIO * self.half_diag_m * w.abs() {
                    return gauss_legendre(a, b, mu_n, tw);
                }
                let (xc, yc) = (-tw.vy_m_s / w, tw.vx_m_s / w);
                let (ix, iy, ir) = rect_integrals(-a - xc, a - xc, -b - yc, b - yc);
                let k = mu_n / (4.0 * a * b) * w.signum();
                Wrench {
                    fx_n: k * iy,
                    fy_n: -k * ix,
                    m_nm: -k * (ir + xc * ix + yc * iy),
                }
            }
        }
    }

    /// The friction moment about the body point `c` (instead of the origin) with the load.
    fn moment_about(&self, tw: &Twist, c: [f64; 2]) -> (Wrench, f64) {
        let f = self.friction_unchecked(tw);
        let mc = f.m_nm - (c[0] * f.fy_n - c[1] * f.fx_n);
        (f, mc)
    }

    /// For a given velocity `v_c` of the body point `c`, the rotation rate at which the friction
    /// moment about `c` vanishes (a free pusher at `c` transmits no moment). Returns the twist
    /// up to a positive scale and the friction load. The moment about `c` decreases
    /// monotonically with the rotation rate (the dissipation is convex), so the bracketed root
    /// on `phi` in `[-pi/2, pi/2]` is unique: `phi` mixes `v_c` (at 0) and a pure rotation about
    /// `c` (at +-pi/2), so the whole real line of rotation rates is covered.
    fn balance_rotation(&self, c: [f64; 2], vc: [f64; 2]) -> Result<(Twist, Wrench), PlannerError> {
        let k = vc[0].hypot(vc[1]) / self.half_diag_m;
        let twist_at = |phi: f64| {
            let (s, co) = phi.sin_cos();
            Twist::new(co * vc[0] + s * k * c[1], co * vc[1] - s * k * c[0], s * k)
        };
        let g = |phi: f64| self.moment_about(&twist_at(phi), c).1;
        let half_pi = std::f64::consts::FRAC_PI_2;
        let phi = brent(g, -half_pi, half_pi, 1e-13).ok_or(PlannerError::NoSolution {
            what: "moment balance about the push point",
        })?;
        let tw = twist_at(phi);
        let (f, mc) = self.moment_about(&tw, c);
        let mu_n_l = self.mu * self.normal_load_n * self.half_diag_m;
        if mc.abs() <= 1e-9 * mu_n_l {
            return Ok((tw, f));
        }
        // The moment jumps across the root: the centre of rotation sits on a support point,
        // whose friction is set-valued. Take the convex combination of the loads either side
        // that balances the moment (that point's friction turning between its two directions).
        let d = 1e-9;
        let (fm, gm) = self.moment_about(&twist_at(phi - d), c);
        let (fp, gp) = self.moment_about(&twist_at(phi + d), c);
        if gm.signum() == gp.signum() || gm == gp {
            return Err(PlannerError::NoSolution {
                what: "moment balance about the push point",
            });
        }
        let lam = gp / (gp - gm);
        let mix = |a: f64, b: f64| lam * a + (1.0 - lam) * b;
        Ok((
            tw,
            Wrench {
                fx_n: mix(fm.fx_n, fp.fx_n),
                fy_n: mix(fm.fy_n, fp.fy_n),
                m_nm: mix(fm.m_nm, fp.m_nm),
            },
        ))
    }
}

impl QuasiStatic for CoulombPatch {
    /// The quasi-static push: the twist whose friction load balances the pusher's force (force
    /// balance `P = -F`, moment balance about the push point `M - c x F = 0`) with the contact
    /// sticking (`v(c) = v_pusher`) when the force lies inside the pusher-box friction cone, else
    /// sliding (force on the cone's edge, only the normal velocities equal). Solved by a
    /// bracketed 1-D root on the rotation rate (sticking), nested in a bracketed 1-D root on
    /// the slip speed (sliding).
    fn solve_contact(&self, contact: &Contact) -> Result<ContactSolution, PlannerError> {
        check_contact(contact)?;
        let n = contact.normal;
        let t = [n[1], -n[0]];
        let vp = contact.pusher_velocity_m_s;
        let vn = vp[0] * n[0] + vp[1] * n[1];
        if vn <= 0.0 {
            return Ok(ContactSolution::separating());
        }
        let c = contact.point_m;
        let mu_p = contact.mu_pusher;
        let pusher_nt = |f: &Wrench| {
            let p = [-f.fx_n, -f.fy_n];
            (p[0] * n[0] + p[1] * n[1], p[0] * t[0] + p[1] * t[1])
        };
        // Sticking: v(c) = v_pusher.
        let (tw, f) = self.balance_rotation(c, vp)?;
        let (pn, pt) = pusher_nt(&f);
        let scale_to = |tw: Twist| {
            let v = tw.point_velocity(c);
            let vn_box = v[0] * n[0] + v[1] * n[1];
            tw.scaled(vn / vn_box)
        };
        // A sticking force that would pull (pn <= 0) is no answer either: the pusher then slides.
        if pn > 0.0 && pt.abs() <= mu_p * pn + 1e-12 * pn {
            return Ok(ContactSolution {
                twist: scale_to(tw),
                force_n: [-f.fx_n, -f.fy_n],
                mode: ContactMode::Sticking,
            });
        }
        // Sliding: the force saturates on the side it wanted, sigma = sign(P_t); the box's push
        // point slips relative to the pusher along -sigma t. psi mixes v_pusher (0) and pure
        // slip (pi/2).
        let sigma = pt.signum();
        let vpm = vp[0].hypot(vp[1]);
        let vc_at = |psi: f64| {
            let (s, co) = f64::sin_cos(psi);
            [
                co * vp[0] - sigma * s * vpm * t[0],
                co * vp[1] - sigma * s * vpm * t[1],
            ]
        };
        let h = |psi: f64| match self.balance_rotation(c, vc_at(psi)) {
            Ok((_, f)) => {
                let (pn, pt) = pusher_nt(&f);
                sigma * (pt - sigma * mu_p * pn)
            }
            Err(_) => f64::NAN,
        };
        let psi =
            brent(h, 0.0, std::f64::consts::FRAC_PI_2, 1e-13).ok_or(PlannerError::NoSolution {
                what: "sliding contact (force on the friction cone)",
            })?;
        let (tw, f) = self.balance_rotation(c, vc_at(psi))?;
        let v = tw.point_velocity(c);
        let vn_box = v[0] * n[0] + v[1] * n[1];
        if pusher_nt(&f).0 <= 0.0 {
            return Ok(ContactSolution::separating());
        }
        if vn_box <= 1e-12 * vpm {
            return Err(PlannerError::NoSolution {
                what: "sliding contact jams (no normal motion)",
            });
        }
        Ok(ContactSolution {
            twist: scale_to(tw),
            force_n: [-f.fx_n, -f.fy_n],
            mode: ContactMode::Sliding,
        })
    }
}

/// Checks a contact's numbers.
/// The viscous `c` that predicts a frictionless normal push at `offset_m` on `edge` exactly
/// under the contact law `law`: `c^2 = u v / w` of its solve at the push's start (the notes'
/// position-controlled form solved for `c`). An offset below 1e-3 of the half edge is
/// evaluated at that value (the `u -> 0` limit).
///
/// # Errors
/// A degenerate size, an offset beyond the edge or not finite, a failed solve, no rotation.
pub(crate) fn equivalent_c_of<L: QuasiStatic>(
    law: &L,
    size: crate::push::BoxSize,
    edge: crate::push::Edge,
    offset_m: f64,
) -> Result<f64, PlannerError> {
    size.check()?;
    finite(offset_m, "offset")?;
    let (_, half_edge_m) = edge.half_extents(size);
    if offset_m.abs() > half_edge_m {
        return Err(PlannerError::OffsetBeyondEdge {
            offset_m,
            half_edge_m,
        });
    }
    let u = if offset_m.abs() < 1e-3 * half_edge_m {
        1e-3 * half_edge_m
    } else {
        offset_m
    };
    let n = edge.inward_normal();
    let sol = law.solve_contact(&Contact {
        point_m: edge.contact_point(size, u),
        normal: n,
        pusher_velocity_m_s: n,
        mu_pusher: 0.0,
    })?;
    let v = sol.twist.vx_m_s * n[0] + sol.twist.vy_m_s * n[1];
    let c2 = u * v / sol.twist.w_rad_s;
    if c2 > 0.0 && c2.is_finite() {
        Ok(c2.sqrt())
    } else {
        Err(PlannerError::NoSolution {
            what: "equivalent c (no rotation)",
        })
    }
}

pub(crate) fn check_contact(contact: &Contact) -> Result<(), PlannerError> {
    for (v, what) in [
        (contact.point_m[0], "contact point x"),
        (contact.point_m[1], "contact point y"),
        (contact.normal[0], "contact normal x"),
        (contact.normal[1], "contact normal y"),
        (contact.pusher_velocity_m_s[0], "pusher velocity x"),
        (contact.pusher_velocity_m_s[1], "pusher velocity y"),
        (contact.mu_pusher, "pusher friction"),
    ] {
        finite(v, what)?;
    }
    let nn = contact.normal[0].hypot(contact.normal[1]);
    if (nn - 1.0).abs() > 1e-9 {
        return Err(PlannerError::BadParameter {
            name: "contact normal length",
            value: nn,
            expected: "1",
        });
    }
    if contact.mu_pusher < 0.0 {
        return Err(PlannerError::BadParameter {
            name: "mu_pusher",
            value: contact.mu_pusher,
            expected: ">= 0",
        });
    }
    Ok(())
}

/// `ln(y + sqrt(x2 + y^2))` times `coef`, with `coef * ln -> 0` when `x2 = 0, y <= 0` (the
/// primitives' continuous extension) and no cancellation for `y < 0`.
#[inline]
fn coef_ln(coef: f64, x2: f64, y: f64, r: f64) -> f64 {
    if coef == 0.0 {
        return 0.0;
    }
    let l = if y >= 0.0 {
        (y + r).ln()
    } else {
        // y + r = x2 / (r - y): exact, no cancellation.
        (x2 / (r - y)).ln()
    };
    if l.is_finite() { coef * l } else { 0.0 }
}

/// The three corner primitives at `(x, y)`: `(P_X, P_Y, P_R)`.
#[inline]
fn primitives(x: f64, y: f64) -> (f64, f64, f64) {
    let (x2, y2) = (x * x, y * y);
    let r = (x2 + y2).sqrt();
    let x2_ly = coef_ln(x2, x2, y, r); // X^2 ln(Y + r)
    let y2_lx = coef_ln(y2, y2, x, r); // Y^2 ln(X + r)
    let px = 0.5 * (y * r + x2_ly);
    let py = 0.5 * (x * r + y2_lx);
    let pr = (2.0 * x * y * r + x * x2_ly + y * y2_lx) / 6.0;
    (px, py, pr)
}

/// `(int X/r, int Y/r, int r)` over `[x0, x1] x [y0, y1]` (coordinates about the centre of
/// rotation).
#[inline]
fn rect_integrals(x0: f64, x1: f64, y0: f64, y1: f64) -> (f64, f64, f64) {
    let p11 = primitives(x1, y1);
    let p01 = primitives(x0, y1);
    let p10 = primitives(x1, y0);
    let p00 = primitives(x0, y0);
    (
        p11.0 - p01.0 - p10.0 + p00.0,
        p11.1 - p01.1 - p10.1 + p00.1,
        p11.2 - p01.2 - p10.2 + p00.2,
    )
}

/// The far-field load on the uniform rectangle by 6 x 6 Gauss-Legendre quadrature.
fn gauss_legendre(a: f64, b: f64, mu_n: f64, tw: &Twist) -> Wrench {
    let mut out = Wrench::default();
    for (xi, wi) in GL6_X.iter().zip(GL6_W) {
        let x = a * xi;
        for (yj, wj) in GL6_X.iter().zip(GL6_W) {
            let y = b * yj;
            let v = tw.point_velocity([x, y]);
            let s = (v[0] * v[0] + v[1] * v[1]).sqrt();
            // Weights sum to 4 over [-1,1]^2: the pressure share is w_i w_j / 4.
            let k = -mu_n * 0.25 * wi * wj / s;
            let (fx, fy) = (k * v[0], k * v[1]);
            out.fx_n += fx;
            out.fy_n += fy;
            out.m_nm += x * fy - y * fx;
        }
    }
    out
}

/// Brent's root finder on `[a, b]`; `None` when `f(a)` and `f(b)` do not bracket a root or a
/// value is NaN.
pub(crate) fn brent(f: impl Fn(f64) -> f64, mut a: f64, mut b: f64, tol: f64) -> Option<f64> {
    let mut fa = f(a);
    let mut fb = f(b);
    if fa.is_nan() || fb.is_nan() {
        return None;
    }
    if fa == 0.0 {
        return Some(a);
    }
    if fb == 0.0 {
        return Some(b);
    }
    if fa.signum() == fb.signum() {
        return None;
    }
    let (mut c, mut fc) = (a, fa);
    let mut d = b - a;
    let mut e = d;
    for _ in 0..200 {
        if fb.signum() == fc.signum() {
            c = a;
            fc = fa;
            d = b - a;
            e = d;
        }
        if fc.abs() < fb.abs() {
            a = b;
            b = c;
            c = a;
            fa = fb;
            fb = fc;
            fc = fa;
        }
        let tol1 = 2.0 * f64::EPSILON * b.abs() + 0.5 * tol;
        let xm = 0.5 * (c - b);
        if xm.abs() <= tol1 || fb == 0.0 {
            return Some(b);
        }
        if e.abs() >= tol1 && fa.abs() > fb.abs() {
            let s = fb / fa;
            let (mut p, mut q);
            if a == c {
                p = 2.0 * xm * s;
                q = 1.0 - s;
            } else {
                let qq = fa / fc;
                let r = fb / fc;
                p = s * (2.0 * xm * qq * (qq - r) - (b - a) * (r - 1.0));
                q = (qq - 1.0) * (r - 1.0) * (s - 1.0);
            }
            if p > 0.0 {
                q = -q;
            }
            p = p.abs();
            if 2.0 * p < (3.0 * xm * q - (tol1 * q).abs()).min((e * q).abs()) {
                e = d;
                d = p / q;
            } else {
                d = xm;
                e = d;
            }
        } else {
            d = xm;
            e = d;
        }
        a = b;
        fa = fb;
        b += if d.abs() > tol1 { d } else { tol1.copysign(xm) };
        fb = f(b);
        if fb.is_nan() {
            return None;
        }
    }
    Some(b)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Brute-force midpoint quadrature on an `n x n` grid: independent of the closed form.
    fn brute(a: f64, b: f64, mu_n: f64, tw: &Twist, n: usize) -> Wrench {
        let mut out = Wrench::default();
        let w = 1.0 / (n * n) as f64;
        for i in 0..n {
            for j in 0..n {
                let x = a * (2.0 * (i as f64 + 0.5) / n as f64 - 1.0);
                let y = b * (2.0 * (j as f64 + 0.5) / n as f64 - 1.0);
                let v = tw.point_velocity([x, y]);
                let s = (v[0] * v[0] + v[1] * v[1]).sqrt();
                if s == 0.0 {
                    continue;
                }
                let k = -mu_n * w / s;
                out.fx_n += k * v[0];
                out.fy_n += k * v[1];
                out.m_nm += x * k * v[1] - y * k * v[0];
            }
        }
        out
    }

    fn twists() -> Vec<Twist> {
        vec![
            Twist::new(0.01, 0.0, 0.0),
            Twist::new(0.0, 0.02, 0.0),
            Twist::new(0.0, 0.0, 1.0),
            Twist::new(0.0, 0.0, -0.5),
            Twist::new(0.01, 0.02, 0.3),  // centre of rotation inside
            Twist::new(0.03, -0.01, 0.4), // just inside/outside
            Twist::new(0.05, 0.02, -0.2), // outside
            Twist::new(0.2, 0.1, 0.15),   // around the far-field switch
            Twist::new(0.5, -0.3, 0.05),  // far
            Twist::new(0.04, 0.0, 1.0),   // on the edge x = 0.04? (y_c = 0.04)
            Twist::new(0.03, -0.05, 1.0), // at a corner (x_c = 0.05, y_c = 0.03)
            Twist::new(0.0, 0.0, 1e-9),   // pure rotation, tiny
            Twist::new(1.0, 0.0, 1e-12),  // nearly pure translation
        ]
    }

    #[test]
    fn closed_form_matches_brute_force_quadrature() {
        let (a, b) = (0.05, 0.03);
        let patch = CoulombPatch::uniform(2.0 * a, 2.0 * b, 0.4, 9.81).unwrap();
        let mu_n = 0.4 * 9.81;
        for tw in twists() {
            let f = patch.friction(&tw).unwrap();
            // 2000 x 2000 midpoint grid: error O(1/n) near the singular point, ~1e-4 relative.
            let g = brute(a, b, mu_n, &tw, 2000);
            let scale_f = mu_n;
            let scale_m = mu_n * a;
            assert!(f.fx_n.is_finite() && f.fy_n.is_finite() && f.m_nm.is_finite());
            assert!(
                (f.fx_n - g.fx_n).abs() < 2e-4 * scale_f,
                "{tw:?}: {f:?} vs {g:?}"
            );
            assert!(
                (f.fy_n - g.fy_n).abs() < 2e-4 * scale_f,
                "{tw:?}: {f:?} vs {g:?}"
            );
            assert!(
                (f.m_nm - g.m_nm).abs() < 2e-4 * scale_m,
                "{tw:?}: {f:?} vs {g:?}"
            );
        }
    }

    #[test]
    fn closed_form_matches_scipy_dblquad() {
        // scipy.integrate.dblquad of the three integrands at epsrel = epsabs = 1e-12 (117 ms
        // in Python for the three; see the bench notes): an independent adaptive quadrature.
        let patch = CoulombPatch::uniform(0.1, 0.06, 0.5, 2.0).unwrap();
        let f = patch.friction(&Twist::new(0.01, 0.02, 0.5)).unwrap();
        let reference = [
            -4.150_038_722_463_822e-1,
            -6.864_145_573_399_097e-1,
            -1.456_240_304_292_92e-2,
        ];
        assert!((f.fx_n - reference[0]).abs() < 1e-12);
        assert!((f.fy_n - reference[1]).abs() < 1e-12);
        assert!((f.m_nm - reference[2]).abs() < 1e-13);
    }

    #[test]
    fn closed_form_and_far_field_agree_at_the_switch() {
        // Around FAR_FIELD_RATIO both methods agree to 1e-12 of mu N (measured: 1e-13; at a
        // ratio of 2 the 6-point rule is off by 1e-8, at 1000 the closed form by 1e-7).
        let (a, b) = (0.06_f64, 0.02_f64);
        let mu_n = 1.0;
        let h = a.hypot(b);
        for ratio in [
            0.7 * FAR_FIELD_RATIO,
            FAR_FIELD_RATIO,
            1.4 * FAR_FIELD_RATIO,
        ] {
            for dir in [0.0_f64, 0.7, 1.9, 3.0] {
                let w = 0.8;
                let v = ratio * h * w;
                let tw = Twist::new(v * dir.cos(), v * dir.sin(), w);
                let (xc, yc) = (-tw.vy_m_s / w, tw.vx_m_s / w);
                let (ix, iy, ir) = rect_integrals(-a - xc, a - xc, -b - yc, b - yc);
                let k = mu_n / (4.0 * a * b);
                let cf = Wrench {
                    fx_n: k * iy,
                    fy_n: -k * ix,
                    m_nm: -k * (ir + xc * ix + yc * iy),
                };
                let gl = gauss_legendre(a, b, mu_n, &tw);
                assert!((cf.fx_n - gl.fx_n).abs() < 1e-12, "{ratio} {dir}");
                assert!((cf.fy_n - gl.fy_n).abs() < 1e-12, "{ratio} {dir}");
                assert!((cf.m_nm - gl.m_nm).abs() < 1e-12 * a, "{ratio} {dir}");
            }
        }
    }

    #[test]
    fn pure_translation_gives_mu_n_against_the_motion_and_no_moment() {
        let patch = CoulombPatch::uniform(0.08, 0.05, 0.3, 5.0).unwrap();
        for ang in [0.0_f64, 0.4, 2.0, -1.2] {
            let f = patch
                .friction(&Twist::new(0.02 * ang.cos(), 0.02 * ang.sin(), 0.0))
                .unwrap();
            assert!((f.fx_n.hypot(f.fy_n) - 1.5).abs() < 1e-12);
            assert!((f.fx_n + 1.5 * ang.cos()).abs() < 1e-12);
            assert!(f.m_nm.abs() < 1e-14);
        }
    }

    #[test]
    fn pure_rotation_about_the_centre_gives_mu_n_mean_radius() {
        // Square of side L: mean |r| = L (sqrt 2 + ln(1 + sqrt 2)) / 6.
        let l = 0.1;
        let patch = CoulombPatch::uniform(l, l, 0.5, 4.0).unwrap();
        let mean_r = l * (2f64.sqrt() + (1.0 + 2f64.sqrt()).ln()) / 6.0;
        assert!((patch.mean_radius_m() - mean_r).abs() < 1e-15);
        let f = patch.friction(&Twist::new(0.0, 0.0, 2.0)).unwrap();
        assert!(f.fx_n.abs() < 1e-15 && f.fy_n.abs() < 1e-15);
        assert!((f.m_nm + 0.5 * 4.0 * mean_r).abs() < 1e-14);
        let f = patch.friction(&Twist::new(0.0, 0.0, -2.0)).unwrap();
        assert!((f.m_nm - 0.5 * 4.0 * mean_r).abs() < 1e-14);
    }

    #[test]
    fn centre_of_rotation_on_corners_and_edges_is_finite() {
        let patch = CoulombPatch::uniform(0.1, 0.06, 0.5, 1.0).unwrap();
        for (xc, yc) in [
            (0.05, 0.03),
            (-0.05, 0.03),
            (0.05, 0.0),
            (0.0, -0.03),
            (0.0, 0.0),
        ] {
            let w = 1.0;
            let tw = Twist::new(yc * w, -xc * w, w);
            let f = patch.friction(&tw).unwrap();
            assert!(f.fx_n.is_finite() && f.fy_n.is_finite() && f.m_nm.is_finite());
            let g = brute(0.05, 0.03, 0.5, &tw, 2000);
            assert!((f.m_nm - g.m_nm).abs() < 1e-4 * 0.5 * 0.05);
        }
        assert!(matches!(
            patch.friction(&Twist::new(f64::NAN, 0.0, 1.0)),
            Err(PlannerError::NotFinite { .. })
        ));
    }

    #[test]
    fn grid_of_support_points_approaches_uniform() {
        let tw = Twist::new(0.01, 0.02, 0.5);
        let u = CoulombPatch::uniform(0.1, 0.06, 0.5, 1.0).unwrap();
        let g4 = CoulombPatch::grid(0.1, 0.06, 4, 0.5, 1.0).unwrap();
        let g64 = CoulombPatch::grid(0.1, 0.06, 64, 0.5, 1.0).unwrap();
        let fu = u.friction(&tw).unwrap();
        let f4 = g4.friction(&tw).unwrap();
        let f64g = g64.friction(&tw).unwrap();
        // The sim's 4 x 4 layout: rotation about the centre within 2 % of the uniform patch (the
        // simulator's design figure). Near the edge the coarse grid is off by more.
        assert!(f4.m_nm.signum() == fu.m_nm.signum());
        let spin = Twist::new(0.0, 0.0, 1.0);
        let (m4, mu) = (
            g4.friction(&spin).unwrap().m_nm,
            u.friction(&spin).unwrap().m_nm,
        );
        assert!((m4 - mu).abs() < 0.02 * mu.abs(), "{m4} {mu}");
        assert!((f64g.m_nm - fu.m_nm).abs() < 2e-3 * fu.m_nm.abs());
        assert!((f64g.fx_n - fu.fx_n).abs() < 2e-3 * 0.5);
        // Pure translation with points: exactly mu N.
        let ft = g4.friction(&Twist::new(0.0, -0.3, 0.0)).unwrap();
        assert!((ft.fy_n - 0.5).abs() < 1e-12 && ft.m_nm.abs() < 1e-14);
        // A rotation about a support point: that point contributes nothing, no NaN.
        let p = [0.1 * (0.5 / 4.0 - 0.5), 0.06 * (0.5 / 4.0 - 0.5)];
        let f = g4.friction(&Twist::new(p[1], -p[0], 1.0)).unwrap();
        assert!(f.m_nm.is_finite() && f.m_nm < 0.0);
    }

    #[test]
    fn equal_points_is_the_grid_for_the_sims_layout() {
        // The simulator's support_points_body for a 0.1 x 0.06 box with the default grid.
        let mut pts = Vec::new();
        for i in 0..4 {
            for j in 0..4 {
                pts.push([
                    0.1 * ((i as f64 + 0.5) / 4.0 - 0.5),
                    0.06 * ((j as f64 + 0.5) / 4.0 - 0.5),
                ]);
            }
        }
        let a = CoulombPatch::equal_points(&pts, 0.3, 2.0).unwrap();
        let b = CoulombPatch::grid(0.1, 0.06, 4, 0.3, 2.0).unwrap();
        let tw = Twist::new(0.003, -0.01, 0.4);
        assert_eq!(a.friction(&tw).unwrap(), b.friction(&tw).unwrap());
    }

    #[test]
    fn equivalent_c_tends_to_the_second_moment_along_the_push_at_zero_offset() {
        // First order about pure translation along y: M = -mu N (w / v) <y^2>, so
        // c^2 = u v / w -> <y^2> = h^2 / 3 for a uniform box of half-depth h.
        for (l, w) in [(0.04, 0.04), (0.12, 0.04), (0.06, 0.1)] {
            let size = crate::push::BoxSize::new(l, w);
            let patch = CoulombPatch::uniform(l, w, 0.5, 1.0).unwrap();
            for edge in crate::push::Edge::ALL {
                let (h, _) = edge.half_extents(size);
                let c = patch.equivalent_c_at(size, edge, 0.0).unwrap();
                let expect = h / 3f64.sqrt();
                assert!(
                    (c - expect).abs() < 0.01 * expect,
                    "{l} {w} {edge:?}: {c} vs {expect}"
                );
            }
        }
        // And it grows with the offset towards (about) M_max / F_max.
        let patch = CoulombPatch::uniform(0.08, 0.08, 0.5, 1.0).unwrap();
        let size = crate::push::BoxSize::new(0.08, 0.08);
        let near = patch
            .equivalent_c_at(size, crate::push::Edge::NegY, 0.038)
            .unwrap();
        assert!((near / patch.equivalent_c_m() - 1.065).abs() < 0.01);
    }

    #[test]
    fn degenerate_patches_are_errors() {
        assert!(matches!(
            CoulombPatch::uniform(0.0, 0.1, 0.5, 1.0),
            Err(PlannerError::DegenerateBox { .. })
        ));
        assert!(matches!(
            CoulombPatch::uniform(0.1, f64::NAN, 0.5, 1.0),
            Err(PlannerError::NotFinite { .. })
        ));
        assert!(CoulombPatch::uniform(0.1, 0.1, -0.5, 1.0).is_err());
        assert!(CoulombPatch::from_points(&[], 0.5, 1.0).is_err());
        assert!(CoulombPatch::grid(0.1, 0.1, 0, 0.5, 1.0).is_err());
    }

    fn contact(u: f64, vel: [f64; 2], mu_p: f64) -> Contact {
        Contact {
            point_m: [u, -0.03],
            normal: [0.0, 1.0],
            pusher_velocity_m_s: vel,
            mu_pusher: mu_p,
        }
    }

    /// The solution satisfies quasi-static equilibrium, the kinematic constraint and the cone.
    /// `slack_n`: the friction of one support point, which is set-valued when the centre of
    /// rotation sits on it (0 for a uniform patch).
    fn check_equilibrium(patch: &CoulombPatch, c: &Contact, sol: &ContactSolution, slack_n: f64) {
        let f = patch.friction(&sol.twist).unwrap();
        let p = sol.force_n;
        let tol = 1e-9 + slack_n;
        assert!((p[0] + f.fx_n).abs() < tol && (p[1] + f.fy_n).abs() < tol);
        let m = c.point_m[0] * p[1] - c.point_m[1] * p[0] + f.m_nm;
        assert!(m.abs() < 1e-9 + 0.1 * slack_n, "moment residual {m}");
        let v = sol.twist.point_velocity(c.point_m);
        let vp = c.pusher_velocity_m_s;
        assert!(
            (v[1] - vp[1]).abs() < 1e-12,
            "normal velocity {v:?} {sol:?} {c:?}"
        );
        let (pn, pt) = (p[1], p[0]);
        assert!(pn > 0.0);
        match sol.mode {
            ContactMode::Sticking => {
                assert!((v[0] - vp[0]).abs() < 1e-9);
                assert!(pt.abs() <= c.mu_pusher * pn + 1e-9);
            }
            ContactMode::Sliding => {
                assert!((pt.abs() - c.mu_pusher * pn).abs() < 1e-9);
                // Friction opposes the slip of the box relative to the pusher.
                assert!(pt * (v[0] - vp[0]) <= 1e-12);
            }
            ContactMode::Separating => panic!("unexpected"),
        }
    }

    #[test]
    fn push_solve_is_in_equilibrium_sticking_and_sliding() {
        let patch = CoulombPatch::uniform(0.1, 0.06, 0.5, 2.0).unwrap();
        let mut modes = Vec::new();
        for u in [0.0, 0.005, 0.02, -0.04, 0.049] {
            for vel in [[0.0, 0.01], [0.004, 0.01], [-0.01, 0.005]] {
                for mu_p in [0.0, 0.2, 1.0] {
                    let c = contact(u, vel, mu_p);
                    let sol = patch.solve_contact(&c).unwrap();
                    check_equilibrium(&patch, &c, &sol, 0.0);
                    modes.push(sol.mode);
                }
            }
        }
        assert!(modes.contains(&ContactMode::Sticking));
        assert!(modes.contains(&ContactMode::Sliding));
        // Central normal push: pure translation at the pusher's speed.
        let sol = patch
            .solve_contact(&contact(0.0, [0.0, 0.01], 0.2))
            .unwrap();
        assert!((sol.twist.vy_m_s - 0.01).abs() < 1e-12 && sol.twist.w_rad_s.abs() < 1e-9);
        assert!((sol.force_n[1] - 1.0).abs() < 1e-9);
        // Pulling away: no push.
        let sol = patch
            .solve_contact(&contact(0.0, [0.0, -0.01], 0.2))
            .unwrap();
        assert_eq!(sol.mode, ContactMode::Separating);
    }

    #[test]
    fn push_solve_with_support_points() {
        let patch = CoulombPatch::grid(0.08, 0.06, 4, 0.3, 1.0).unwrap();
        for u in [0.0, 0.01, -0.03] {
            let c = contact(u, [0.002, 0.01], 0.2);
            let sol = patch.solve_contact(&c).unwrap();
            check_equilibrium(&patch, &c, &sol, 0.3 / 16.0);
        }
    }

    #[test]
    fn brent_finds_roots_and_refuses_non_brackets() {
        let r = brent(|x| x * x * x - 2.0, 0.0, 3.0, 1e-14).unwrap();
        assert!((r - 2f64.cbrt()).abs() < 1e-12);
        assert!(brent(|x| x * x + 1.0, -1.0, 1.0, 1e-12).is_none());
    }
}
