//! The viscous quasi-static model (paper section III-B, eqs. (2)-(8)): friction replaced by
//! damping, `F = alpha1 v` and `M = alpha2 w` once transients are ignored.
//!
//! Two forms of the same model:
//! - **force-controlled** (eqs. (6)-(8)): a force of constant magnitude `|F|`, normal to the
//!   pushed face and fixed in body axes, at lever arm `u`; the centre moves on a circle of radius
//!   `alpha2 / (alpha1 |u|)`, a straight line at `u = 0`.
//! - **position-controlled** (notes, III-B): the push point moves at `v_n` along the normal;
//!   `|F| = v_n / (1/alpha1 + u^2/alpha2)`, `w = u v_n / (c^2 + u^2)`,
//!   `v = v_n c^2 / (c^2 + u^2)`, with `c^2 = alpha2 / alpha1`. Its kinematics depend on `c`
//!   alone.
//!
//! The general contact (any pusher velocity, pusher-box friction) is linear in this model:
//! `v(c) = A F` with `A = I / alpha1 + (J c)(J c)^T / alpha2` symmetric positive definite.

use serde::{Deserialize, Serialize};
use slp_hal::PlanarPose;

use crate::coulomb::check_contact;
use crate::error::{PlannerError, finite};
use crate::push::{Contact, ContactMode, ContactSolution, Edge, QuasiStatic, Twist, advance};

/// The viscous model's parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Viscous {
    /// Translational damping `alpha1`, N s / m.
    pub alpha1: f64,
    /// Rotational damping `alpha2`, N m s / rad.
    pub alpha2: f64,
}

/// The body motion of a position-controlled normal push (notes, III-B).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NormalPush {
    /// Speed of the box centre along the push direction, m/s: `v_n c^2 / (c^2 + u^2)`.
    pub speed_m_s: f64,
    /// Rotation rate, rad/s: `u v_n / (c^2 + u^2)`.
    pub w_rad_s: f64,
}

impl NormalPush {
    /// The kinematics of a position-controlled normal push at lever arm `u_m` and normal speed
    /// `v_n_m_s` for a box of parameter `c_m` (`c^2 = alpha2 / alpha1`). No force needed.
    #[must_use]
    pub fn from_c(c_m: f64, u_m: f64, v_n_m_s: f64) -> Self {
        let c2 = c_m * c_m;
        let d = c2 + u_m * u_m;
        Self {
            speed_m_s: v_n_m_s * c2 / d,
            w_rad_s: u_m * v_n_m_s / d,
        }
    }

    /// The body twist of this push on `edge` (centre velocity along the edge's inward normal).
    #[must_use]
    pub fn twist(&self, edge: Edge) -> Twist {
        let n = edge.inward_normal();
        Twist::new(self.speed_m_s * n[0], self.speed_m_s * n[1], self.w_rad_s)
    }
}

impl Viscous {
    /// Damping coefficients; both must be finite and positive.
    ///
    /// # Errors
    /// [`PlannerError::NotFinite`] or [`PlannerError::BadParameter`].
    pub fn new(alpha1: f64, alpha2: f64) -> Result<Self, PlannerError> {
        finite(alpha1, "alpha1")?;
        finite(alpha2, "alpha2")?;
        for (name, value) in [("alpha1", alpha1), ("alpha2", alpha2)] {
            if value <= 0.0 {
                return Err(PlannerError::BadParameter {
                    name,
                    value,
                    expected: "> 0",
                });
            }
        }
        Ok(Self { alpha1, alpha2 })
    }

    /// `c = sqrt(alpha2 / alpha1)`, metres: the length that sets a position-controlled push's
    /// kinematics.
    #[must_use]
    pub fn c_m(&self) -> f64 {
        (self.alpha2 / self.alpha1).sqrt()
    }

    /// The pusher force of a position-controlled normal push: `|F| = v_n / (1/alpha1 +
    /// u^2/alpha2)`.
    #[must_use]
    pub fn normal_push_force_n(&self, u_m: f64, v_n_m_s: f64) -> f64 {
        v_n_m_s / (1.0 / self.alpha1 + u_m * u_m / self.alpha2)
    }

    /// The kinematics of a force-controlled normal push (eqs. (6)-(8) differentiated): centre
    /// speed `|F| / alpha1`, rotation rate `|F| u / alpha2`.
    #[must_use]
    pub fn force_push(&self, u_m: f64, force_n: f64) -> NormalPush {
        NormalPush {
            speed_m_s: force_n / self.alpha1,
            w_rad_s: force_n * u_m / self.alpha2,
        }
    }

    /// The pose after a force-controlled push of `duration_s` (eqs. (6)-(8)): force `force_n`
    /// along the inward normal of `edge`, fixed in body axes, at lever arm `u_m`.
    ///
    /// Eqs. (6)-(8) are written for a force along body +y (edge [`Edge::NegY`]); another edge is
    /// the same push in a body frame turned by `beta` with `R(beta) (0, 1) = n`. Below a rotation
    /// of 1e-4 rad the chord form of the same arc replaces (6)-(7), whose difference of cosines
    /// over `u` loses digits as `u -> 0` (the `u = 0` limit is the straight line at
    /// `|F| / alpha1`).
    ///
    /// # Errors
    /// Non-finite inputs.
    pub fn force_controlled(
        &self,
        start: PlanarPose,
        edge: Edge,
        u_m: f64,
        force_n: f64,
        duration_s: f64,
    ) -> Result<PlanarPose, PlannerError> {
        if !start.is_finite() {
            return Err(PlannerError::NotFinite { what: "start pose" });
        }
        finite(u_m, "offset")?;
        finite(force_n, "force")?;
        finite(duration_s, "duration")?;
        let n = edge.inward_normal();
        let beta = (-n[0]).atan2(n[1]);
        let th0 = start.theta_rad + beta;
        let dth = force_n * u_m * duration_s / self.alpha2; // eq. (8)
        let pose = if dth.abs() >= 1e-4 {
            let th = th0 + dth;
            let r = self.alpha2 / (self.alpha1 * u_m);
            PlanarPose::new(
                start.x_m + r * (th.cos() - th0.cos()), // eq. (6)
                start.y_m + r * (th.sin() - th0.sin()), // eq. (7)
                start.theta_rad + dth,
            )
        } else {
            advance(start, self.force_push(u_m, force_n).twist(edge), duration_s)
        };
        Ok(pose)
    }

    /// The pose after a position-controlled normal push: the push point moves at `v_n_m_s` along
    /// the normal for `duration_s`. Equal to [`Viscous::force_controlled`] with the force of
    /// [`Viscous::normal_push_force_n`].
    ///
    /// # Errors
    /// Non-finite inputs.
    pub fn position_controlled(
        &self,
        start: PlanarPose,
        edge: Edge,
        u_m: f64,
        v_n_m_s: f64,
        duration_s: f64,
    ) -> Result<PlanarPose, PlannerError> {
        if !start.is_finite() {
            return Err(PlannerError::NotFinite { what: "start pose" });
        }
        finite(u_m, "offset")?;
        finite(v_n_m_s, "pusher speed")?;
        finite(duration_s, "duration")?;
        let k = NormalPush::from_c(self.c_m(), u_m, v_n_m_s);
        Ok(advance(start, k.twist(edge), duration_s))
    }
}

impl QuasiStatic for Viscous {
    /// Sticking `F = A^-1 v_p` when inside the friction cone; else the force on the cone's edge
    /// `F = f (n + sigma mu_p t)` with `f` from the normal-velocity constraint. Frictionless
    /// contact (`mu_p = 0`) and a normal pusher velocity give the notes' position-controlled
    /// formulas.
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
        let jc = [-c[1], c[0]];
        let (i1, i2) = (1.0 / self.alpha1, 1.0 / self.alpha2);
        let a = [
            [i1 + i2 * jc[0] * jc[0], i2 * jc[0] * jc[1]],
            [i2 * jc[0] * jc[1], i1 + i2 * jc[1] * jc[1]],
        ];
        let twist_of =
            |f: [f64; 2]| Twist::new(f[0] * i1, f[1] * i1, (jc[0] * f[0] + jc[1] * f[1]) * i2);
        let det = a[0][0] * a[1][1] - a[0][1] * a[1][0];
        let f_stick = [
            (a[1][1] * vp[0] - a[0][1] * vp[1]) / det,
            (-a[1][0] * vp[0] + a[0][0] * vp[1]) / det,
        ];
        let fn_ = f_stick[0] * n[0] + f_stick[1] * n[1];
        let ft = f_stick[0] * t[0] + f_stick[1] * t[1];
        let mu_p = contact.mu_pusher;
        // A sticking force that would pull (fn <= 0) is no answer: the pusher slides instead.
        if fn_ > 0.0 && ft.abs() <= mu_p * fn_ * (1.0 + 1e-12) {
            return Ok(ContactSolution {
                twist: twist_of(f_stick),
                force_n: f_stick,
                mode: ContactMode::Sticking,
            });
        }
        let sigma = ft.signum();
        let d = [n[0] + sigma * mu_p * t[0], n[1] + sigma * mu_p * t[1]];
        let ad = [
            a[0][0] * d[0] + a[0][1] * d[1],
            a[1][0] * d[0] + a[1][1] * d[1],
        ];
        let nad = n[0] * ad[0] + n[1] * ad[1];
        if nad <= 0.0 {
            return Err(PlannerError::NoSolution {
                what: "sliding contact jams (no normal motion)",
            });
        }
        let f = vn / nad;
        let force = [f * d[0], f * d[1]];
        Ok(ContactSolution {
            twist: twist_of(force),
            force_n: force,
            mode: ContactMode::Sliding,
        })
    }
}

/// The viscous model with its centre of friction moved off the box's centre: by `shift_m`
/// along the pushed face's inward normal (towards where the box is pushed).
///
/// A pusher above the table tilts the box's weight towards the leading side: the horizontal
/// push at height `z_p` and the friction at the table make a moment `F z_p` that the pressure
/// balances by moving its centre forward by `F z_p / (m g)`, about `mu z_p` (up to 16 mm for
/// `mu = 0.8` and the mission's 2 cm push height; the simulator's rigid box on its support
/// grid does this). The damping then acts about that point: the rotation of a normal push is
/// the centred model's (the lever arm is still the offset `u`), but the box's centre drifts
/// sideways by `w * shift` (measured against the simulator in `docs/planner-notes.md`). `shift_m = 0`
/// is [`Viscous`] itself.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ShiftedViscous {
    /// The dampings, about the centre of friction.
    pub viscous: Viscous,
    /// Forward shift of the centre of friction along the pushed face's inward normal, m.
    pub shift_m: f64,
}

impl ShiftedViscous {
    /// # Errors
    /// A non-finite shift.
    pub fn new(viscous: Viscous, shift_m: f64) -> Result<Self, PlannerError> {
        finite(shift_m, "centre-of-friction shift")?;
        Ok(Self { viscous, shift_m })
    }
}

impl QuasiStatic for ShiftedViscous {
    fn solve_contact(&self, contact: &Contact) -> Result<ContactSolution, PlannerError> {
        check_contact(contact)?;
        let n = contact.normal;
        let pf = [self.shift_m * n[0], self.shift_m * n[1]];
        let shifted = Contact {
            point_m: [contact.point_m[0] - pf[0], contact.point_m[1] - pf[1]],
            ..*contact
        };
        let mut s = self.viscous.solve_contact(&shifted)?;
        // The twist about the centre of friction, moved to the body origin.
        let w = s.twist.w_rad_s;
        s.twist.vx_m_s += w * pf[1];
        s.twist.vy_m_s -= w * pf[0];
        Ok(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::push::{BoxSize, Push, PusherMotion, simulate};

    fn close(a: PlanarPose, b: PlanarPose, tol_m: f64, tol_rad: f64) -> bool {
        (a.x_m - b.x_m).abs() < tol_m
            && (a.y_m - b.y_m).abs() < tol_m
            && (a.theta_rad - b.theta_rad).abs() < tol_rad
    }

    #[test]
    fn force_and_position_forms_agree_on_every_edge_and_offset() {
        let m = Viscous::new(2.0, 2.0 * 0.03 * 0.03).unwrap();
        let start = PlanarPose::new(0.4, -0.1, 0.7);
        for edge in Edge::ALL {
            for u in [-0.04, -0.01, 0.0, 1e-7, 0.002, 0.03] {
                let v_n = 0.01;
                let f = m.normal_push_force_n(u, v_n);
                let a = m.force_controlled(start, edge, u, f, 5.0).unwrap();
                let b = m.position_controlled(start, edge, u, v_n, 5.0).unwrap();
                assert!(close(a, b, 1e-12, 1e-12), "{edge:?} {u}: {a:?} {b:?}");
                // The generic contact solve gives the same push.
                let push = Push {
                    start,
                    size: BoxSize::new(0.1, 0.1),
                    edge,
                    offset_m: u,
                    motion: PusherMotion::BodyNormal { speed_m_s: v_n },
                    duration_s: 5.0,
                    pusher_radius_m: 0.01,
                };
                let out = simulate(&m, &push).unwrap();
                assert!(close(out.pose, b, 1e-12, 1e-12));
                assert!((out.mean_force_n - f).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn u_zero_is_a_straight_line_at_force_over_alpha1() {
        let m = Viscous::new(4.0, 0.01).unwrap();
        let start = PlanarPose::new(0.0, 0.0, 0.3);
        let p = m
            .force_controlled(start, Edge::NegY, 0.0, 2.0, 3.0)
            .unwrap();
        // Speed 0.5 m/s along body +y rotated by 0.3.
        assert!((p.x_m + 1.5 * 0.3f64.sin()).abs() < 1e-14);
        assert!((p.y_m - 1.5 * 0.3f64.cos()).abs() < 1e-14);
        assert_eq!(p.theta_rad, 0.3);
        // Continuity with small u.
        let q = m
            .force_controlled(start, Edge::NegY, 1e-6, 2.0, 3.0)
            .unwrap();
        // Arc of radius 2500 m over 1.5 m: 0.45 mm from the line.
        assert!(close(p, q, 1e-3, 1e-3));
    }

    #[test]
    fn circle_radius_is_alpha2_over_alpha1_u() {
        let m = Viscous::new(3.0, 0.006).unwrap();
        let u = 0.02;
        let r = 0.006 / (3.0 * u);
        let start = PlanarPose::new(0.1, 0.2, -0.4);
        // Centre of the circle for NegY: x0 - r cos th0, y0 - r sin th0.
        let (cx, cy) = (0.1 - r * (-0.4f64).cos(), 0.2 - r * (-0.4f64).sin());
        for t in [0.5, 1.0, 4.0] {
            let p = m.force_controlled(start, Edge::NegY, u, 1.0, t).unwrap();
            assert!(((p.x_m - cx).hypot(p.y_m - cy) - r).abs() < 1e-12);
        }
    }

    /// Eqs. (2)-(4) with a small mass, RK4: after the transient (time constant m / alpha1) the
    /// dynamics follow the quasi-static solution.
    #[test]
    fn analytic_solution_matches_dynamics_with_small_mass() {
        let (a1, a2) = (2.0, 2.0 * 0.025f64.powi(2));
        let m = Viscous::new(a1, a2).unwrap();
        let mass = 1e-3;
        let (l, w) = (0.08, 0.05);
        let inertia = mass * (l * l + w * w) / 12.0;
        for edge in Edge::ALL {
            for u in [0.0, 0.01, -0.02] {
                let f = 0.03;
                let n = edge.inward_normal();
                let start = PlanarPose::new(0.2, 0.1, 0.5);
                let rhs = |s: &[f64; 6]| -> [f64; 6] {
                    let (sn, cs) = s[2].sin_cos();
                    let fx = f * (cs * n[0] - sn * n[1]);
                    let fy = f * (sn * n[0] + cs * n[1]);
                    [
                        s[3],
                        s[4],
                        s[5],
                        (fx - a1 * s[3]) / mass,       // eq. (2)
                        (fy - a1 * s[4]) / mass,       // eq. (3), alpha1 (the paper's typo fixed)
                        (u * f - a2 * s[5]) / inertia, // eq. (4)
                    ]
                };
                let mut s = [start.x_m, start.y_m, start.theta_rad, 0.0, 0.0, 0.0];
                let t_end = 2.0;
                let steps = 100_000;
                let h = t_end / steps as f64;
                for _ in 0..steps {
                    let k1 = rhs(&s);
                    let add = |s: &[f64; 6], k: &[f64; 6], c: f64| {
                        let mut o = *s;
                        for i in 0..6 {
                            o[i] += c * k[i];
                        }
                        o
                    };
                    let k2 = rhs(&add(&s, &k1, 0.5 * h));
                    let k3 = rhs(&add(&s, &k2, 0.5 * h));
                    let k4 = rhs(&add(&s, &k3, h));
                    for i in 0..6 {
                        s[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
                    }
                }
                let q = m.force_controlled(start, edge, u, f, t_end).unwrap();
                // Lag: speed * m / alpha1 = 0.015 * 5e-4 ~ 8e-6 m; rotation lag alike.
                assert!(
                    close(q, PlanarPose::new(s[0], s[1], s[2]), 2e-5, 1e-3),
                    "{edge:?} {u}: {q:?} vs {s:?}"
                );
            }
        }
    }

    #[test]
    fn viscous_contact_cone_and_straight_push() {
        let m = Viscous::new(2.0, 2.0 * 0.03f64.powi(2)).unwrap();
        let c = Contact {
            point_m: [0.03, -0.03],
            normal: [0.0, 1.0],
            pusher_velocity_m_s: [0.0, 0.01],
            mu_pusher: 0.2,
        };
        let s = m.solve_contact(&c).unwrap();
        let v = s.twist.point_velocity(c.point_m);
        assert!((v[1] - 0.01).abs() < 1e-15);
        assert!(s.force_n[0].abs() <= 0.2 * s.force_n[1] + 1e-15);
        let frictionless = m
            .solve_contact(&Contact {
                mu_pusher: 0.0,
                ..c
            })
            .unwrap();
        assert!((frictionless.force_n[1] - m.normal_push_force_n(0.03, 0.01)).abs() < 1e-15);
        // A straight push through the middle translates the box by the pusher's travel.
        let push = Push {
            start: PlanarPose::new(0.0, 0.0, 0.0),
            size: BoxSize::new(0.06, 0.06),
            edge: Edge::NegY,
            offset_m: 0.0,
            motion: PusherMotion::WorldStraight {
                velocity_m_s: [0.0, 0.01],
                mu_pusher: 0.2,
            },
            duration_s: 5.0,
            pusher_radius_m: 0.01,
        };
        let out = simulate(&m, &push).unwrap();
        assert!(close(out.pose, PlanarPose::new(0.0, 0.05, 0.0), 1e-9, 1e-9));
    }

    /// A shifted centre of friction keeps a normal push's rotation and speed along the normal
    /// and adds the sideways drift `w * shift`; zero shift is the centred model.
    #[test]
    fn shifted_centre_keeps_rotation_and_drifts_sideways() {
        let m = Viscous::new(2.0, 2.0 * 0.025f64.powi(2)).unwrap();
        for edge in Edge::ALL {
            let c = Contact {
                point_m: edge.contact_point(BoxSize::new(0.1, 0.06), 0.02),
                normal: edge.inward_normal(),
                pusher_velocity_m_s: [
                    0.01 * edge.inward_normal()[0],
                    0.01 * edge.inward_normal()[1],
                ],
                mu_pusher: 0.0,
            };
            let a = m.solve_contact(&c).unwrap();
            let b = ShiftedViscous::new(m, 0.012)
                .unwrap()
                .solve_contact(&c)
                .unwrap();
            let z = ShiftedViscous::new(m, 0.0)
                .unwrap()
                .solve_contact(&c)
                .unwrap();
            assert_eq!(a, z);
            assert!((a.twist.w_rad_s - b.twist.w_rad_s).abs() < 1e-15);
            let t = edge.tangent();
            let dv = [
                b.twist.vx_m_s - a.twist.vx_m_s,
                b.twist.vy_m_s - a.twist.vy_m_s,
            ];
            let w = a.twist.w_rad_s;
            assert!((dv[0] - 0.012 * w * t[0]).abs() < 1e-15, "{edge:?} {dv:?}");
            assert!((dv[1] - 0.012 * w * t[1]).abs() < 1e-15);
        }
        assert!(ShiftedViscous::new(m, f64::NAN).is_err());
    }

    #[test]
    fn bad_parameters_are_errors() {
        assert!(Viscous::new(0.0, 1.0).is_err());
        assert!(Viscous::new(1.0, f64::NAN).is_err());
        let m = Viscous::new(1.0, 1.0).unwrap();
        assert!(
            m.force_controlled(PlanarPose::default(), Edge::PosX, f64::NAN, 1.0, 1.0)
                .is_err()
        );
    }
}
