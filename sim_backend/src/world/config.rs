//! The simulator's settings ([`SimConfig`]) and who computes the table's friction
//! ([`TableFriction`]).

use crate::SimError;

/// Simulator settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimConfig {
    /// Physics and control rate, Hz. One control tick is one physics step. Default 1000.
    pub rate_hz: f64,
    /// Effective Coulomb coefficient between the pusher (sphere and stem) and a box. Default 0.2:
    /// a smooth steel or plastic ball on cardboard or wood is about 0.2 to 0.3; the planner's
    /// push model assumes this is known and small. With [`TableFriction::Planar`] it acts in the
    /// plane of the table only (along the face, in the planar solve); with
    /// [`TableFriction::Rapier`] it is rapier's 3-D cone.
    pub pusher_box_friction: f64,
    /// Effective Coulomb coefficient between two boxes. Default 0.3.
    pub box_box_friction: f64,
    /// Support points along each side of a box's bottom face (`n x n` in all) for a box whose
    /// scenario `support` is `"uniform"` (the default); the other layouts have their own counts.
    /// Default 4; see the `world` module docs for why.
    pub support_grid: usize,
    /// rapier solver iterations (substeps) per step. Default 4.
    pub solver_iterations: usize,
    /// Bandwidth of each joint's servo, Hz: rapier acceleration-based gains `omega^2`, `2 omega`
    /// per joint. Default 200: the joints are coupled through the arm's mass matrix, so the
    /// slowest closed-loop mode is well below this (measured: a 0.3 rad/s step settles within
    /// 1 % in about 30 ms; at 50 Hz it rings at about 25 Hz for 100 ms).
    pub servo_bandwidth_hz: f64,
    /// Largest lead of a joint's integrated set-point over its measured angle, rad (anti-windup
    /// when a joint is blocked or saturated). Default 0.05.
    pub max_following_error_rad: f64,
    /// rapier's length unit, metres: scales its contact slop (0.5 % of it) and prediction
    /// distance (2 %). Default 0.1, so boxes sink at most about 0.5 mm into the table.
    pub length_unit_m: f64,
    /// Factor on each box's roll and pitch inertia (about its horizontal body axes; yaw keeps
    /// the solid box's). Default 1000. rapier's soft contacts act like springs whose stiffness
    /// is proportional to each contact's effective mass, and a support point's vertical
    /// effective mass falls with its distance from the centre through the roll and pitch
    /// inertia. With the solid box's inertia (factor 1) a 12 x 5 cm box at rest carries 0.39 N
    /// on its four inner supports and 0.15 N on its corners instead of 0.245 N on each, so its
    /// frictional moment is too small: spun on the table it turns 17 % farther than Coulomb
    /// friction over its grid says. The coupling of a support's vertical effective mass through
    /// roll and pitch is at most `6 / factor` of `1/m` for any box (3 per axis, from the solid
    /// box's inertia), 0.6 % at 1000; the `sim_physics` tests' boxes then carry 0.244-0.249 N on
    /// every support. Only the
    /// tilting dynamics slow down: a box settles on its supports in about 0.2 s, and a push's
    /// tipping moment still shifts the load forward, fully within 0.1 s of contact (20 ms at
    /// factor 1; a 12 x 5 cm box at friction 0.8 pushed on its long face).
    pub tilt_inertia_scale: f64,
    /// Factor on each box's yaw inertia (about its vertical axis). Default 1: the solid box's,
    /// `m (l^2 + w^2) / 12`; a hollow box, or one whose load sits at its walls, has up to about
    /// 2.5 times that (0.4 for one loaded at its middle). A quasi-static push does not depend on
    /// it; inertia shows only in how a box coasts, is knocked and stops.
    pub yaw_inertia_scale: f64,
    /// Who computes the table's friction on the boxes. Default [`TableFriction::Planar`].
    pub table_friction: TableFriction,
}

/// How the table's Coulomb friction on a box's support points is computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TableFriction {
    /// slp's planar solve of each box's friction over its supports with maximal dissipation:
    /// each sliding support's friction is `mu N` against its slip (rapier's table contacts are
    /// frictionless). Half of a step's friction is applied before rapier's step and half after
    /// it, each with the last step's normal impulses, as impulses at the supports (so their
    /// tipping moment acts on the box too). The pose then moves with the mean of the velocities
    /// before and after the friction, which is exact for a box sliding to rest, and the pusher's
    /// contact, the other boxes' and the hinges, solved inside rapier's step, answer the first
    /// half within the step. Each half's friction is the one of the twist the pusher allows
    /// while it pushes the box (its velocity at the contact, along the contact normal, no less
    /// than the pusher's), so a pushed box moves as quasi-static Coulomb friction says whatever
    /// its inertia: taken at the free twist instead, a 4 cm box pushed 0.35 off centre turned
    /// 82.1-86.4 degrees in 5 cm over a sixteenfold range of yaw inertia, 83.2-83.5 with it.
    /// See the `world` module docs.
    #[default]
    Planar,
    /// rapier's own friction at each support contact: it caps the impulse that would stop the
    /// point, so a sliding point's friction opposes its slip weighted by its effective mass
    /// (see the `world` module docs). Kept to measure that against.
    Rapier,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            rate_hz: 1000.0,
            pusher_box_friction: 0.2,
            box_box_friction: 0.3,
            support_grid: 4,
            solver_iterations: 4,
            servo_bandwidth_hz: 200.0,
            max_following_error_rad: 0.05,
            length_unit_m: 0.1,
            tilt_inertia_scale: 1000.0,
            yaw_inertia_scale: 1.0,
            table_friction: TableFriction::Planar,
        }
    }
}

impl SimConfig {
    /// Checks every field's range.
    ///
    /// # Errors
    /// [`SimError::BadConfig`] naming the first field out of range.
    pub(super) fn validate(&self) -> Result<(), SimError> {
        let bad = |field, value, expected| SimError::BadConfig {
            field,
            value,
            expected,
        };
        if !(self.rate_hz.is_finite() && self.rate_hz >= 10.0 && self.rate_hz <= 100_000.0) {
            return Err(bad("rate_hz", self.rate_hz, "in [10, 100000] Hz"));
        }
        for (field, v) in [
            ("pusher_box_friction", self.pusher_box_friction),
            ("box_box_friction", self.box_box_friction),
        ] {
            if !(v.is_finite() && (0.0..=2.0).contains(&v)) {
                return Err(bad(field, v, "in [0, 2]"));
            }
        }
        if !(1..=16).contains(&self.support_grid) {
            return Err(bad("support_grid", self.support_grid as f64, "in 1..=16"));
        }
        if !(1..=64).contains(&self.solver_iterations) {
            return Err(bad(
                "solver_iterations",
                self.solver_iterations as f64,
                "in 1..=64",
            ));
        }
        if !(self.servo_bandwidth_hz.is_finite() && self.servo_bandwidth_hz > 0.0) {
            return Err(bad(
                "servo_bandwidth_hz",
                self.servo_bandwidth_hz,
                "positive",
            ));
        }
        if !(self.max_following_error_rad.is_finite() && self.max_following_error_rad > 0.0) {
            return Err(bad(
                "max_following_error_rad",
                self.max_following_error_rad,
                "positive",
            ));
        }
        if !(self.length_unit_m.is_finite() && self.length_unit_m > 0.0) {
            return Err(bad("length_unit_m", self.length_unit_m, "positive"));
        }
        if !(self.tilt_inertia_scale.is_finite()
            && (1.0..=1.0e6).contains(&self.tilt_inertia_scale))
        {
            return Err(bad(
                "tilt_inertia_scale",
                self.tilt_inertia_scale,
                "in [1, 1e6]",
            ));
        }
        if !(self.yaw_inertia_scale.is_finite() && (0.1..=10.0).contains(&self.yaw_inertia_scale)) {
            return Err(bad(
                "yaw_inertia_scale",
                self.yaw_inertia_scale,
                "in [0.1, 10]",
            ));
        }
        Ok(())
    }
}
