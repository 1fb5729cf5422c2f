//! Two boxes joined by a hinge (a revolute joint about the vertical axis): the viscous
//! quasi-static model of [`crate::viscous`] extended to the pair, and a learner for its
//! parameters.
//!
//! # The model
//! Each box `i` keeps its own viscous resistance, the diagonal "resistance matrix"
//! `R_i = diag(alpha1_i, alpha1_i, alpha2_i)` on its twist `xi_i = (v_i, w_i)` (centre velocity,
//! rotation rate): friction wrench `-R_i xi_i` about the box's centre. The pin at the anchor
//! transmits a force `lambda` (on the pushed box; `-lambda` on the other) and makes the anchor's
//! velocity the same in both boxes:
//!
//! ```text
//! G xi = 0,   G = [ I  J r_p | -I  -J r_o ]        (2 rows; r = anchor minus centre, J r = (-r_y, r_x))
//! ```
//!
//! The pusher acts on the pushed box `p` at the contact point `c`. Quasi-static balance is
//! `R xi = G^T lambda + W_d^T F`, with `W_d` the wrench of the pusher force's direction(s) at
//! `c`. With `xi = R^-1 (G^T lambda + W_d^T F)` the unknowns reduce to `(lambda, F)` and the
//! constraints (pin, and the contact's velocity rows `W_c`) give the Schur complement
//!
//! ```text
//! [G; W_c] R^-1 [G; W_d]^T (lambda, F) = (0, 0, v_contact)
//! ```
//!
//! a 4 x 4 system (sticking contact: the contact point moves with the pusher, `W_c = W_d` = the
//! two point-velocity rows; sliding: the normal row only, the force on the friction cone's edge
//! `d = n + sigma mu t`). For sticking and for a frictionless pusher it is exactly the KKT
//! system of "minimise the dissipation `xi^T R xi` subject to the pin and the contact's velocity
//! constraint", so the system matrix is symmetric positive definite: `G` has `-I` in the other
//! box's columns, so no combination of its rows is a contact row, and `R` is positive definite.
//! No bend is singular (straight pair, anchor at a corner, push line through the anchor are
//! ordinary cases); the tests check each against an independent solution.
//!
//! Kinematics of a position-controlled push depend on the four parameters only through
//! `c_0`, `c_1` and the ratio `alpha1_1 / alpha1_0`; the force scales with `alpha1_0`.
//!
//! # Pushes
//! [`HingedPair::simulate`] integrates a [`PairPush`] (one box of the pair pushed with either
//! [`PusherMotion`]): [`PusherMotion::BodyNormal`] with RK4 on `(x_p, y_p, theta_p, bend)`
//! (steps of at most [`BODY_NORMAL_STEP_M`] of pusher travel; the pushed box's body twist
//! depends on the bend alone; a step
//! in which the bend reaches a limit is cut where it does, so the lock's kink costs no accuracy;
//! [`HingedPair::simulate_times`] gives the outcomes at several durations from one integration);
//! [`PusherMotion::WorldStraight`] with the midpoint steps and the contact re-closing of
//! [`crate::push::simulate`]. The other box's pose is always rebuilt from the pushed box's pose
//! and the bend, so the anchor never drifts apart.
//!
//! Where the boxes touch, [`HingedPair::with_bend_limits`] (from [`HingedPair::bend_range`])
//! turns the contact into a one-sided lock: at a limit, while the push drives the bend further,
//! the pair moves as one rigid body (one more row in the Schur system, the lock's moment).
//! Without limits the boxes pass through each other and [`PairOutcome::overlapped`] says so.
//!
//! # Viscous against Coulomb
//! Viscous damping grows with speed and Coulomb friction does not, so in a Coulomb world a box
//! dragged slowly by the hinge resists more, relative to the pushed one, than one viscous
//! coefficient per box says. [`HingedPair::coulomb_equivalent`] scales each box's damping by
//! its own mean speed over the push (iterated). Against the simulator
//! (`tests/hinged_sim.rs`, six arm pushes of the built-in `hinged-pair`) the pair with the
//! pusher-speed equivalent is off by up to 8.6 mm (mean 3.3), the speed-scaled one by up to
//! 2.2 mm (mean 1.4), which is what the single-box model achieves on the lone box (2.8, 1.4).
//!
//! # The articulated configuration
//! A pair is one object with four coordinates, [`ArticulatedPose`]: box 0's pose (the base) and
//! the bend `theta_1 - theta_0`. [`HingedPair::poses`] and [`HingedPair::config`] convert.
//!
//! # Learning
//! [`PairEkf`]: the iterated EKF of [`crate::learner::LogEkf`] on the four log-dampings, with
//! both boxes' observed final poses (6 rows) and, when there is one, the mean pusher force.
//! Without a force the overall scale is unobserved (its covariance stays at the prior), exactly
//! as for one box: the kinematics fix `c_0`, `c_1` and `alpha1_1 / alpha1_0`.
//! [`PairEkf::with_speed_scaling`] learns the same four numbers as parameters at 1 m/s through
//! [`HingedPair::coulomb_equivalent`] (the boxes' friction loads and `c`s).
//!
//! # For the planner and the executor
//! - State: a detected pair is one articulated object, [`ArticulatedPose`] (box 0's pose and the
//!   bend), 4 coordinates instead of 6; the RRT samples the base pose as for a box and the bend
//!   uniformly in the free range ([`HingedPair::bend_range`] with the collision margin), and its
//!   goal test takes both boxes' goal poses ([`HingedPair::poses`]).
//! - Steering: a push of either box is a [`PairPush`]; [`HingedPair::simulate`] (or
//!   [`PairEkf::predict`]) gives both boxes' poses, so one primitive moves two footprints.
//! - Collisions: [`HingedPair::footprints`] against the other boxes and the table as for two
//!   boxes; the pair's own two footprints are not tested against each other (the bend limits
//!   keep them apart); the pusher path is the pushed box's, so [`PairPush::single`] gives the
//!   single-box [`Push`] for the existing reach and sweep checks.
//! - Switching mid-mission: when the hinge detector reports `[a, b]` with an anchor, build the
//!   pair with [`HingedPair::from_world_anchor`] from the last observed poses, add the limits,
//!   seed its learner from the two single-box filters ([`PairEkf::from_single`]) and replan.
//!
//! [`PusherMotion`]: crate::push::PusherMotion
//! [`PusherMotion::BodyNormal`]: crate::push::PusherMotion::BodyNormal
//! [`PusherMotion::WorldStraight`]: crate::push::PusherMotion::WorldStraight
//! [`Push`]: crate::push::Push

mod ekf;
mod geometry;
mod pair;
mod rollout;
mod solve;

pub use ekf::{
    PAIR_LOAD_RATIO_BOUND, PairEkf, PairEstimate, PairObservation, SPEED_SCALING_ITERATIONS,
    c_bound_m, c_lower_bound_m,
};
pub use pair::{
    ANCHOR_TOLERANCE_M, ArticulatedPose, BendRange, HingedPair, LIMIT_EPS_RAD, PairOutcome,
    PairPush, PairSolution,
};
pub use rollout::BODY_NORMAL_STEP_M;
