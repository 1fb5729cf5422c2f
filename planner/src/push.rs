//! The push vocabulary shared by every motion model: body twists and wrenches, the four edges of a
//! box, a push primitive, the contact between pusher and box, and the integrator that turns a
//! quasi-static contact law into the box's final pose.
//!
//! # Frames
//! Body axes: origin at the box's centre (its centre of mass), x along its length, y along its
//! width. World: the table frame of [`PlanarPose`]. A [`Twist`] and a [`Wrench`] are in body axes.

use serde::{Deserialize, Serialize};
use slp_hal::PlanarPose;

use crate::error::{PlannerError, finite, positive};

/// A planar rigid-body velocity in body axes: the velocity of the body origin and the rotation
/// rate about z.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Twist {
    /// Body-origin velocity along body x, m/s.
    pub vx_m_s: f64,
    /// Body-origin velocity along body y, m/s.
    pub vy_m_s: f64,
    /// Rotation rate about z, rad/s (counter-clockwise positive).
    pub w_rad_s: f64,
}

impl Twist {
    /// A twist from its three components.
    #[must_use]
    pub const fn new(vx_m_s: f64, vy_m_s: f64, w_rad_s: f64) -> Self {
        Self {
            vx_m_s,
            vy_m_s,
            w_rad_s,
        }
    }

    /// Velocity of the body point `p` (body axes).
    #[must_use]
    pub fn point_velocity(&self, p: [f64; 2]) -> [f64; 2] {
        [
            self.vx_m_s - self.w_rad_s * p[1],
            self.vy_m_s + self.w_rad_s * p[0],
        ]
    }

    /// The twist times `k`.
    #[must_use]
    pub fn scaled(&self, k: f64) -> Self {
        Self::new(self.vx_m_s * k, self.vy_m_s * k, self.w_rad_s * k)
    }
}

/// A planar force and moment about the body origin, in body axes.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Wrench {
    /// Force along body x, N.
    pub fx_n: f64,
    /// Force along body y, N.
    pub fy_n: f64,
    /// Moment about z through the body origin, N m.
    pub m_nm: f64,
}

/// The face of the box the pusher pushes, named by that face's outward normal in body axes. The
/// pusher pushes along the opposite direction (into the box).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Edge {
    /// The face at `x = +length/2`; the push goes along `-x`.
    PosX,
    /// The face at `y = +width/2`; the push goes along `-y`.
    PosY,
    /// The face at `x = -length/2`; the push goes along `+x`.
    NegX,
    /// The face at `y = -width/2`; the push goes along `+y` (the case of eqs. (6)-(8)).
    NegY,
}

impl Edge {
    /// All four edges.
    pub const ALL: [Self; 4] = [Self::PosX, Self::PosY, Self::NegX, Self::NegY];

    /// The inward unit normal `n` (the push direction) in body axes.
    #[must_use]
    pub const fn inward_normal(self) -> [f64; 2] {
        match self {
            Self::PosX => [-1.0, 0.0],
            Self::PosY => [0.0, -1.0],
            Self::NegX => [1.0, 0.0],
            Self::NegY => [0.0, 1.0],
        }
    }

    /// The unit tangent `t = (n_y, -n_x)` along which the offset is measured. With this choice
    /// `t x n = 1`, so a positive offset `u` is a positive lever arm: the push turns the box
    /// counter-clockwise (moment `u |F|`, eq. (8)).
    #[must_use]
    pub const fn tangent(self) -> [f64; 2] {
        let n = self.inward_normal();
        [n[1], -n[0]]
    }

    /// Half the box's extent along the push direction and half the edge's length.
    #[must_use]
    pub fn half_extents(self, size: BoxSize) -> (f64, f64) {
        match self {
            Self::PosX | Self::NegX => (0.5 * size.length_m, 0.5 * size.width_m),
            Self::PosY | Self::NegY => (0.5 * size.width_m, 0.5 * size.length_m),
        }
    }

    /// The body point at offset `offset_m` on this face: `-h n + u t`.
    #[must_use]
    pub fn contact_point(self, size: BoxSize, offset_m: f64) -> [f64; 2] {
        let (h, _) = self.half_extents(size);
        let n = self.inward_normal();
        let t = self.tangent();
        [-h * n[0] + offset_m * t[0], -h * n[1] + offset_m * t[1]]
    }
}

/// A box's footprint.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BoxSize {
    /// Along body x, metres.
    pub length_m: f64,
    /// Along body y, metres.
    pub width_m: f64,
}

impl BoxSize {
    /// A footprint; not validated (see [`BoxSize::check`]).
    #[must_use]
    pub const fn new(length_m: f64, width_m: f64) -> Self {
        Self { length_m, width_m }
    }

    /// # Errors
    /// [`PlannerError::NotFinite`] or [`PlannerError::DegenerateBox`] for a size that is not
    /// finite and positive.
    pub fn check(self) -> Result<Self, PlannerError> {
        finite(self.length_m, "box length")?;
        finite(self.width_m, "box width")?;
        if self.length_m > 0.0 && self.width_m > 0.0 {
            Ok(self)
        } else {
            Err(PlannerError::DegenerateBox {
                length_m: self.length_m,
                width_m: self.width_m,
            })
        }
    }
}

/// How the pusher moves during a push.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum PusherMotion {
    /// The paper's primitive (eqs. (6)-(8)): the pusher stays at the push point of the face and
    /// pushes along the face's normal, so the force is normal and fixed in body axes (the
    /// pusher follows the turning box: a curved path in the world, frictionless along the face).
    /// `speed_m_s` is the push point's speed along the normal.
    BodyNormal {
        /// Normal speed of the push point, m/s (positive: into the box).
        speed_m_s: f64,
    },
    /// A scripted push: the pusher centre moves on a straight world line at constant velocity,
    /// with pusher-box Coulomb friction `mu_pusher`; the contact may stick or slide, and is lost
    /// when the pusher slides off the face.
    WorldStraight {
        /// Pusher velocity in the world frame, m/s.
        velocity_m_s: [f64; 2],
        /// Pusher-box friction coefficient (the simulator's default is 0.2).
        mu_pusher: f64,
    },
}

/// A push primitive: where the box is, which face is pushed where, how the pusher moves and for
/// how long.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Push {
    /// The box's pose at the start.
    pub start: PlanarPose,
    /// The box's footprint.
    pub size: BoxSize,
    /// The pushed face.
    pub edge: Edge,
    /// Signed offset of the initial push point from the face's midpoint along
    /// [`Edge::tangent`], metres: the lever arm `u` of eq. (8).
    pub offset_m: f64,
    /// The pusher's motion.
    pub motion: PusherMotion,
    /// Push duration, seconds.
    pub duration_s: f64,
    /// Radius of the (spherical) pusher, metres; it matters only for
    /// [`PusherMotion::WorldStraight`], where the contact is the foot of the pusher centre on the
    /// face.
    pub pusher_radius_m: f64,
}

impl Push {
    /// Checks every field: finite, positive size, offset on the edge, non-zero motion, and a
    /// pusher that moves into the face.
    ///
    /// # Errors
    /// The matching [`PlannerError`].
    pub fn check(&self) -> Result<(), PlannerError> {
        if !self.start.is_finite() {
            return Err(PlannerError::NotFinite { what: "start pose" });
        }
        self.size.check()?;
        finite(self.offset_m, "offset")?;
        finite(self.duration_s, "duration")?;
        finite(self.pusher_radius_m, "pusher radius")?;
        if self.pusher_radius_m < 0.0 {
            return Err(PlannerError::BadParameter {
                name: "pusher_radius_m",
                value: self.pusher_radius_m,
                expected: ">= 0",
            });
        }
        let (_, half_edge_m) = self.edge.half_extents(self.size);
        if self.offset_m.abs() > half_edge_m {
            return Err(PlannerError::OffsetBeyondEdge {
                offset_m: self.offset_m,
                half_edge_m,
            });
        }
        let speed = match self.motion {
            PusherMotion::BodyNormal { speed_m_s } => {
                finite(speed_m_s, "pusher speed")?;
                if speed_m_s < 0.0 {
                    return Err(PlannerError::NotPushing {
                        normal_speed_m_s: speed_m_s,
                    });
                }
                speed_m_s
            }
            PusherMotion::WorldStraight {
                velocity_m_s,
                mu_pusher,
            } => {
                finite(velocity_m_s[0], "pusher velocity x")?;
                finite(velocity_m_s[1], "pusher velocity y")?;
                finite(mu_pusher, "pusher friction")?;
                if mu_pusher < 0.0 {
                    return Err(PlannerError::BadParameter {
                        name: "mu_pusher",
                        value: mu_pusher,
                        expected: ">= 0",
                    });
                }
                let n = rotate(self.start.theta_rad, self.edge.inward_normal());
                let vn = velocity_m_s[0] * n[0] + velocity_m_s[1] * n[1];
                let speed = velocity_m_s[0].hypot(velocity_m_s[1]);
                if speed > 0.0 && vn <= 0.0 {
                    return Err(PlannerError::NotPushing {
                        normal_speed_m_s: vn,
                    });
                }
                speed
            }
        };
        if speed == 0.0 || self.duration_s <= 0.0 {
            return Err(PlannerError::ZeroLengthPush {
                speed_m_s: speed,
                duration_s: self.duration_s,
            });
        }
        Ok(())
    }

    /// The pusher's displacement over the push if it moved freely: its speed times the duration.
    #[must_use]
    pub fn pusher_travel_m(&self) -> f64 {
        let speed = match self.motion {
            PusherMotion::BodyNormal { speed_m_s } => speed_m_s,
            PusherMotion::WorldStraight { velocity_m_s, .. } => {
                velocity_m_s[0].hypot(velocity_m_s[1])
            }
        };
        speed * self.duration_s
    }
}

/// The pusher-box contact in body axes, for one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Contact {
    /// Contact point on the face, body axes, metres.
    pub point_m: [f64; 2],
    /// Inward unit normal of the face (the push direction), body axes.
    pub normal: [f64; 2],
    /// Velocity of the pusher at the contact, body axes (the world velocity rotated into the
    /// body's axes), m/s.
    pub pusher_velocity_m_s: [f64; 2],
    /// Pusher-box friction coefficient. 0 means frictionless: only the normal speed matters.
    pub mu_pusher: f64,
}

/// How the contact behaves in a [`ContactSolution`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ContactMode {
    /// The push point moves with the pusher (force inside the friction cone).
    Sticking,
    /// The pusher slides along the face (force on the edge of the friction cone).
    Sliding,
    /// The pusher does not press on the face: no force, the box stays.
    Separating,
}

/// The quasi-static answer to a contact: the box's twist and the pusher's force on it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactSolution {
    /// The box's twist, body axes.
    pub twist: Twist,
    /// The pusher's force on the box, body axes, N.
    pub force_n: [f64; 2],
    /// Sticking, sliding or separating.
    pub mode: ContactMode,
}

impl ContactSolution {
    /// No contact: the box rests.
    #[must_use]
    pub const fn separating() -> Self {
        Self {
            twist: Twist::new(0.0, 0.0, 0.0),
            force_n: [0.0, 0.0],
            mode: ContactMode::Separating,
        }
    }
}

/// A quasi-static contact law: given the pusher's velocity at a contact, the box's twist. Both
/// the Coulomb and the viscous model implement it, so one integrator serves both.
pub trait QuasiStatic {
    /// Solves the contact.
    ///
    /// # Errors
    /// When the law's solve fails (it never returns NaN).
    fn solve_contact(&self, contact: &Contact) -> Result<ContactSolution, PlannerError>;
}

/// A contact law about a centre moved to `d_m` from the footprint's centre (body axes): `inner`
/// solved with the contact point taken from there, its twist moved back to the footprint's
/// centre. A Coulomb box whose centre of mass is off the middle is `OffsetCentre` of the
/// centred box's law.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OffsetCentre<L> {
    /// The law about the moved centre.
    pub inner: L,
    /// Where the centre is, from the footprint's centre, body axes, m.
    pub d_m: [f64; 2],
}

impl<L: QuasiStatic> QuasiStatic for OffsetCentre<L> {
    fn solve_contact(&self, contact: &Contact) -> Result<ContactSolution, PlannerError> {
        let d = self.d_m;
        let mut c = *contact;
        c.point_m = [c.point_m[0] - d[0], c.point_m[1] - d[1]];
        let mut s = self.inner.solve_contact(&c)?;
        let t = s.twist;
        s.twist = Twist::new(
            t.vx_m_s + t.w_rad_s * d[1],
            t.vy_m_s - t.w_rad_s * d[0],
            t.w_rad_s,
        );
        Ok(s)
    }
}

/// The result of integrating a push.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PushOutcome {
    /// The box's pose at the end of the push.
    pub pose: PlanarPose,
    /// The mean magnitude of the pusher's force over the time in contact, N.
    pub mean_force_n: f64,
    /// The time the pusher was in contact, s.
    pub contact_time_s: f64,
}

/// Rotates `v` by `theta`.
#[must_use]
pub(crate) fn rotate(theta: f64, v: [f64; 2]) -> [f64; 2] {
    let (s, c) = theta.sin_cos();
    [c * v[0] - s * v[1], s * v[0] + c * v[1]]
}

/// `sin(x) / x`, exact at 0.
fn sinc(x: f64) -> f64 {
    if x.abs() < 1e-4 {
        1.0 - x * x / 6.0
    } else {
        x.sin() / x
    }
}

/// The pose reached from `pose` by holding the body twist constant for `dt_s`: the SE(2)
/// exponential. The origin moves on a circular arc; the chord form `T sinc(wT/2) R(theta +
/// wT/2) v` has no division by `w`, so the straight-line limit `w -> 0` (the u = 0 limit of
/// eqs. (6)-(7)) is exact.
#[must_use]
pub fn advance(pose: PlanarPose, twist: Twist, dt_s: f64) -> PlanarPose {
    let half = 0.5 * twist.w_rad_s * dt_s;
    let k = dt_s * sinc(half);
    let d = rotate(pose.theta_rad + half, [twist.vx_m_s, twist.vy_m_s]);
    PlanarPose::new(
        pose.x_m + k * d[0],
        pose.y_m + k * d[1],
        pose.theta_rad + 2.0 * half,
    )
}

/// Steps of the [`PusherMotion::WorldStraight`] integrator per push.
pub const STRAIGHT_STEPS: usize = 200;

/// Integrates a push with a quasi-static contact law.
///
/// [`PusherMotion::BodyNormal`] is one contact solve (frictionless contact, normal speed) and the
/// exact SE(2) exponential of its constant body twist. [`PusherMotion::WorldStraight`] is
/// integrated with [`STRAIGHT_STEPS`] midpoint steps; after each step the box is moved along the
/// face normal so the pusher just touches the face again (closing the integrator's constraint
/// drift, penetration or a gap below a tenth of a step's travel), and contact ends when the
/// pusher slides off the face or falls behind it.
///
/// # Errors
/// [`Push::check`]'s errors, and the contact law's.
pub fn simulate<L: QuasiStatic + ?Sized>(
    law: &L,
    push: &Push,
) -> Result<PushOutcome, PlannerError> {
    push.check()?;
    let n = push.edge.inward_normal();
    match push.motion {
        PusherMotion::BodyNormal { speed_m_s } => {
            let contact = Contact {
                point_m: push.edge.contact_point(push.size, push.offset_m),
                normal: n,
                pusher_velocity_m_s: [speed_m_s * n[0], speed_m_s * n[1]],
                mu_pusher: 0.0,
            };
            let sol = law.solve_contact(&contact)?;
            let pose = advance(push.start, sol.twist, push.duration_s);
            check_pose(pose)?;
            Ok(PushOutcome {
                pose,
                mean_force_n: sol.force_n[0].hypot(sol.force_n[1]),
                contact_time_s: push.duration_s,
            })
        }
        PusherMotion::WorldStraight {
            velocity_m_s,
            mu_pusher,
        } => {
            let (h, half_edge) = push.edge.half_extents(push.size);
            let r = push.pusher_radius_m;
            let c0 = push
                .start
                .transform_point(push.edge.contact_point(push.size, push.offset_m));
            let n0 = rotate(push.start.theta_rad, n);
            // Pusher centre: one radius outside the face, behind the push point.
            let q0 = [c0[0] - r * n0[0], c0[1] - r * n0[1]];
            let dt = push.duration_s / STRAIGHT_STEPS as f64;
            let mut pose = push.start;
            let mut force_sum = 0.0;
            let mut contact_time = 0.0;
            // A gap below a tenth of a step's travel is integration drift, not separation.
            let speed = velocity_m_s[0].hypot(velocity_m_s[1]);
            let tol = 1e-9 + 1e-6 * h + 0.1 * speed * dt;
            // The contact at time t for box pose `p`: None when the pusher is off the face.
            let contact_at = |p: PlanarPose, t: f64| -> Option<(Contact, f64)> {
                let q = [q0[0] + velocity_m_s[0] * t, q0[1] + velocity_m_s[1] * t];
                let qb = p.inverse_transform_point(q);
                let foot = [qb[0] + r * n[0], qb[1] + r * n[1]];
                let depth = foot[0] * n[0] + foot[1] * n[1] + h;
                let t_dir = push.edge.tangent();
                let u = foot[0] * t_dir[0] + foot[1] * t_dir[1];
                if depth < -tol || u.abs() > half_edge {
                    return None;
                }
                let v = rotate(-p.theta_rad, velocity_m_s);
                Some((
                    Contact {
                        point_m: [-h * n[0] + u * t_dir[0], -h * n[1] + u * t_dir[1]],
                        normal: n,
                        pusher_velocity_m_s: v,
                        mu_pusher,
                    },
                    depth,
                ))
            };
            for k in 0..STRAIGHT_STEPS {
                let t = k as f64 * dt;
                let Some((c, _)) = contact_at(pose, t) else {
                    continue;
                };
                let s1 = law.solve_contact(&c)?;
                if s1.mode == ContactMode::Separating {
                    continue;
                }
                let mid = advance(pose, s1.twist, 0.5 * dt);
                let s2 = match contact_at(mid, t + 0.5 * dt) {
                    Some((c2, _)) => law.solve_contact(&c2)?,
                    None => s1,
                };
                pose = advance(pose, s2.twist, dt);
                force_sum += s2.force_n[0].hypot(s2.force_n[1]) * dt;
                contact_time += dt;
                if let Some((_, depth)) = contact_at(pose, t + dt) {
                    let nw = rotate(pose.theta_rad, n);
                    pose.x_m += depth * nw[0];
                    pose.y_m += depth * nw[1];
                }
            }
            check_pose(pose)?;
            Ok(PushOutcome {
                pose,
                mean_force_n: if contact_time > 0.0 {
                    force_sum / contact_time
                } else {
                    0.0
                },
                contact_time_s: contact_time,
            })
        }
    }
}

/// Integrates a push where the pusher centre follows a given world path: `path_m[k]` at time
/// `k * dt_s`, linear in between, with pusher-box friction `mu_pusher` on `edge` (the contact is
/// the foot of the pusher centre on that face, lost when the pusher is off the face or behind
/// it). Midpoint steps, one per path segment, with the same constraint-drift correction as
/// [`PusherMotion::WorldStraight`]. This is how a box responds to a pusher that does not follow
/// it: the executor sends a pusher path computed beforehand, and the box may turn differently.
///
/// # Errors
/// A degenerate size, a path of fewer than two points or with a non-finite point, a non-finite
/// or non-positive step or radius, and the contact law's errors.
#[allow(clippy::too_many_arguments)]
pub fn simulate_pusher_path<L: QuasiStatic + ?Sized>(
    law: &L,
    start: PlanarPose,
    size: BoxSize,
    edge: Edge,
    path_m: &[[f64; 2]],
    dt_s: f64,
    pusher_radius_m: f64,
    mu_pusher: f64,
) -> Result<PushOutcome, PlannerError> {
    size.check()?;
    check_pose(start)?;
    if path_m.len() < 2 {
        return Err(PlannerError::BadParameter {
            name: "pusher path points",
            value: path_m.len() as f64,
            expected: ">= 2",
        });
    }
    if path_m
        .iter()
        .any(|p| !(p[0].is_finite() && p[1].is_finite()))
    {
        return Err(PlannerError::NotFinite {
            what: "pusher path",
        });
    }
    for (name, v) in [("dt_s", dt_s), ("pusher radius", pusher_radius_m)] {
        positive(v, name)?;
    }
    finite(mu_pusher, "pusher friction")?;
    let n = edge.inward_normal();
    let t_dir = edge.tangent();
    let (h, half_edge) = edge.half_extents(size);
    let r = pusher_radius_m;
    let at = |t: f64| -> ([f64; 2], [f64; 2]) {
        let s = (t / dt_s).clamp(0.0, (path_m.len() - 1) as f64);
        let i = (s.floor() as usize).min(path_m.len() - 2);
        let f = s - i as f64;
        let (a, b) = (path_m[i], path_m[i + 1]);
        (
            [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])],
            [(b[0] - a[0]) / dt_s, (b[1] - a[1]) / dt_s],
        )
    };
    let contact_at = |p: PlanarPose, t: f64, tol: f64| -> Option<(Contact, f64)> {
        let (q, v) = at(t);
        let qb = p.inverse_transform_point(q);
        let foot = [qb[0] + r * n[0], qb[1] + r * n[1]];
        let depth = foot[0] * n[0] + foot[1] * n[1] + h;
        let u = foot[0] * t_dir[0] + foot[1] * t_dir[1];
        if depth < -tol || u.abs() > half_edge {
            return None;
        }
        Some((
            Contact {
                point_m: [-h * n[0] + u * t_dir[0], -h * n[1] + u * t_dir[1]],
                normal: n,
                pusher_velocity_m_s: rotate(-p.theta_rad, v),
                mu_pusher,
            },
            depth,
        ))
    };
    let mut pose = start;
    let mut force_sum = 0.0;
    let mut contact_time = 0.0;
    for k in 0..path_m.len() - 1 {
        let t = k as f64 * dt_s;
        let (_, v) = at(t);
        let tol = 1e-9 + 1e-6 * h + 0.1 * v[0].hypot(v[1]) * dt_s;
        let Some((c, _)) = contact_at(pose, t, tol) else {
            continue;
        };
        let s1 = law.solve_contact(&c)?;
        if s1.mode == ContactMode::Separating {
            continue;
        }
        let mid = advance(pose, s1.twist, 0.5 * dt_s);
        let s2 = match contact_at(mid, t + 0.5 * dt_s, tol) {
            Some((c2, _)) => law.solve_contact(&c2)?,
            None => s1,
        };
        pose = advance(pose, s2.twist, dt_s);
        force_sum += s2.force_n[0].hypot(s2.force_n[1]) * dt_s;
        contact_time += dt_s;
        if let Some((_, depth)) = contact_at(pose, t + dt_s, tol) {
            let nw = rotate(pose.theta_rad, n);
            pose.x_m += depth * nw[0];
            pose.y_m += depth * nw[1];
        }
    }
    check_pose(pose)?;
    Ok(PushOutcome {
        pose,
        mean_force_n: if contact_time > 0.0 {
            force_sum / contact_time
        } else {
            0.0
        },
        contact_time_s: contact_time,
    })
}

fn check_pose(pose: PlanarPose) -> Result<(), PlannerError> {
    if pose.is_finite() {
        Ok(())
    } else {
        Err(PlannerError::NoSolution {
            what: "push integration left the finite range",
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A straight path sampled as points gives the straight-line integrator's answer, and
    /// degenerate paths are errors.
    #[test]
    fn pusher_path_integrator_matches_straight_push() {
        let law = crate::viscous::Viscous::new(2.0, 2.0 * 0.03f64.powi(2)).unwrap();
        let start = PlanarPose::new(0.1, 0.2, 0.4);
        let size = BoxSize::new(0.1, 0.06);
        let edge = Edge::NegY;
        let r = 0.015;
        let n0 = rotate(start.theta_rad, edge.inward_normal());
        let v = [0.02 * (n0[0] + 0.3 * n0[1]), 0.02 * (n0[1] - 0.3 * n0[0])];
        let push = Push {
            start,
            size,
            edge,
            offset_m: 0.02,
            motion: PusherMotion::WorldStraight {
                velocity_m_s: v,
                mu_pusher: 0.2,
            },
            duration_s: 2.0,
            pusher_radius_m: r,
        };
        let a = simulate(&law, &push).unwrap();
        let c0 = start.transform_point(edge.contact_point(size, 0.02));
        let q0 = [c0[0] - r * n0[0], c0[1] - r * n0[1]];
        let steps = STRAIGHT_STEPS;
        let dt = 2.0 / steps as f64;
        let path: Vec<[f64; 2]> = (0..=steps)
            .map(|k| [q0[0] + v[0] * dt * k as f64, q0[1] + v[1] * dt * k as f64])
            .collect();
        let b = simulate_pusher_path(&law, start, size, edge, &path, dt, r, 0.2).unwrap();
        assert!((a.pose.x_m - b.pose.x_m).abs() < 1e-9, "{a:?} {b:?}");
        assert!((a.pose.y_m - b.pose.y_m).abs() < 1e-9);
        assert!((a.pose.theta_rad - b.pose.theta_rad).abs() < 1e-9);
        assert!((a.mean_force_n - b.mean_force_n).abs() < 1e-9);
        assert!(simulate_pusher_path(&law, start, size, edge, &path[..1], dt, r, 0.2).is_err());
        let mut bad = path.clone();
        bad[3][0] = f64::NAN;
        assert!(simulate_pusher_path(&law, start, size, edge, &bad, dt, r, 0.2).is_err());
        assert!(simulate_pusher_path(&law, start, size, edge, &path, 0.0, r, 0.2).is_err());
        assert!(
            simulate_pusher_path(&law, start, BoxSize::new(0.0, 0.1), edge, &path, dt, r, 0.2)
                .is_err()
        );
    }

    #[test]
    fn tangent_cross_normal_is_one_and_contact_on_face() {
        let size = BoxSize::new(0.1, 0.06);
        for e in Edge::ALL {
            let n = e.inward_normal();
            let t = e.tangent();
            assert!((t[0] * n[1] - t[1] * n[0] - 1.0).abs() < 1e-15);
            let (h, _) = e.half_extents(size);
            let c = e.contact_point(size, 0.01);
            assert!((c[0] * n[0] + c[1] * n[1] + h).abs() < 1e-15);
            // Lever arm: c x n = u.
            assert!((c[0] * n[1] - c[1] * n[0] - 0.01).abs() < 1e-15);
        }
    }

    #[test]
    fn advance_matches_fine_euler() {
        let p0 = PlanarPose::new(0.1, -0.2, 0.3);
        let tw = Twist::new(0.02, -0.01, 0.7);
        let exact = advance(p0, tw, 2.0);
        let mut p = p0;
        let n = 200_000;
        for _ in 0..n {
            p = advance(p, Twist::new(tw.vx_m_s, tw.vy_m_s, 0.0), 2.0 / n as f64);
            p.theta_rad += tw.w_rad_s * 2.0 / n as f64;
        }
        assert!((p.x_m - exact.x_m).abs() < 1e-6);
        assert!((p.y_m - exact.y_m).abs() < 1e-6);
        assert!((p.theta_rad - exact.theta_rad).abs() < 1e-9);
    }
}
