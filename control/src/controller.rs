//! The controller of one tick: interpolate -> inverse kinematics -> PD -> safety, as a pure,
//! allocation-free `step`, and the check that accepts or rejects a trajectory before it starts.

use nalgebra::Vector3;
use slp_hal::{ArmCommand, ArmState, JointVec, N_JOINTS, TimestampNs};

use crate::ik::{IkError, IkSolver, IkTarget};
use crate::interpolator::{Interpolator, Trajectory};
use crate::pd::{PdGains, PdLoop};

/// Safety limits the controller enforces on every reference and trajectory.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafetyConfig {
    /// Height of the table plane in the world frame, m.
    pub table_z_m: f64,
    /// The pusher's surface must stay this far above the table, m: the pusher centre never goes
    /// below `table_z_m + radius + margin`.
    pub pusher_margin_m: f64,
    /// A trajectory must start within this distance of the pusher's measured position, m.
    pub start_tolerance_m: f64,
    /// A running trajectory is aborted (the arm holds) when inverse kinematics misses the
    /// reference by more than this, m.
    pub ik_abort_error_m: f64,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            table_z_m: 0.0,
            pusher_margin_m: 0.002,
            start_tolerance_m: 0.005,
            ik_abort_error_m: 0.003,
        }
    }
}

/// Controller settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControllerConfig {
    /// PD gains.
    pub gains: PdGains,
    /// Damped-least-squares iterations per tick, warm-started from the previous tick.
    pub ik_iterations_per_tick: usize,
    /// Safety limits.
    pub safety: SafetyConfig,
    /// Sampling step of the trajectory check, s (nominal timeline).
    pub check_step_s: f64,
    /// The check slows a trajectory down until no joint needs more than this fraction of its
    /// velocity limit from the feed-forward alone, leaving the rest to the PD correction.
    pub velocity_margin: f64,
    /// The arm's joint acceleration limits, rad/s^2, where it has them
    /// ([`slp_hal::ArmInfo::acceleration_max_rad_s2`]; `None`: not limited).
    pub acceleration_max_rad_s2: Option<JointVec>,
    /// ... and the fraction of them the check lets a trajectory's joint path need, leaving the
    /// rest to the PD correction.
    pub acceleration_margin: f64,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            gains: PdGains::default(),
            ik_iterations_per_tick: 3,
            safety: SafetyConfig::default(),
            check_step_s: 0.005,
            velocity_margin: 0.8,
            acceleration_max_rad_s2: None,
            acceleration_margin: 0.8,
        }
    }
}

/// Why a trajectory was refused or stopped. `Copy`, no `String`: it is produced on the
/// real-time path.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum RejectReason {
    /// The first waypoint is not where the pusher is.
    #[error("trajectory starts {distance_m:.4} m from the pusher (tolerance {tolerance_m} m)")]
    StartTooFar {
        /// Distance between the first waypoint and the pusher, m.
        distance_m: f64,
        /// The tolerance, m.
        tolerance_m: f64,
    },
    /// A reference would put the pusher below the table plus margin.
    #[error(
        "at t = {t_s:.3} s the pusher centre would be at z = {z_m:.4} m, below the minimum {min_z_m:.4} m"
    )]
    BelowTable {
        /// Nominal time of the sample, s.
        t_s: f64,
        /// The reference height, m.
        z_m: f64,
        /// The lowest allowed height, m.
        min_z_m: f64,
    },
    /// Inverse kinematics found no valid joint configuration along the path.
    #[error("at t = {t_s:.3} s the reference {target_m:?} is not reachable: {reason}")]
    Unreachable {
        /// Nominal time of the sample, s.
        t_s: f64,
        /// The reference, m.
        target_m: [f64; 3],
        /// Which constraint failed.
        reason: &'static str,
    },
    /// Inverse kinematics lost the reference while the trajectory ran.
    #[error("inverse kinematics missed the reference by {error_m:.4} m at t = {t_s:.3} s; holding")]
    TrackingLost {
        /// Time into the trajectory, s.
        t_s: f64,
        /// Position error of the IK solution, m.
        error_m: f64,
    },
}

/// What the check found; kept with the trajectory and reported.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CheckReport {
    /// The trajectory's sequence number.
    pub seq: u64,
    /// Factor the timeline was stretched by to respect the joint velocity limits (1 = as sent).
    pub time_scale: f64,
    /// Duration after scaling, s.
    pub duration_s: f64,
    /// Largest |qd_i| / vel_max_i the nominal timeline needed.
    pub peak_velocity_ratio: f64,
    /// Largest joint acceleration of the nominal timeline's joint path, rad/s^2 (second
    /// differences of the IK chain over the check's grid, from rest).
    pub peak_acceleration_rad_s2: f64,
    /// Largest |qdd_i| / acc_max_i of the nominal timeline (0 without acceleration limits).
    pub peak_acceleration_ratio: f64,
    /// Largest tool tilt along the path, rad.
    pub max_tilt_rad: f64,
    /// Lowest point of the arm's links along the path, m.
    pub min_link_z_m: f64,
    /// Joint configuration at the end of the path.
    pub q_end: JointVec,
}

/// A trajectory that passed [`check_trajectory`]: it may be started.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CheckedTrajectory {
    interpolator: Interpolator,
    /// What the check found.
    pub report: CheckReport,
}

impl CheckedTrajectory {
    /// The interpolator, time-scaled.
    #[must_use]
    pub fn interpolator(&self) -> &Interpolator {
        &self.interpolator
    }
}

/// `value <= limit`, false for NaN: a NaN distance must fail every safety check.
fn within(value: f64, limit: f64) -> bool {
    value <= limit
}

/// The constraint an IK error names, as a static string (no allocation).
fn ik_reason(e: &IkError) -> &'static str {
    match e {
        IkError::Unreachable { reason, .. } => reason,
        IkError::Violated { constraint, .. } => constraint,
        IkError::NotFinite => "not finite",
    }
}

fn min_pusher_z(ik: &IkSolver, safety: &SafetyConfig) -> f64 {
    safety.table_z_m + ik.kinematics().pusher_radius_m() + safety.pusher_margin_m
}

/// Checks `trajectory` from the joint configuration `q_start` and prepares it: every sample along
/// the path (every `check_step_s`) must be above the table plus margin, reachable by a continuous
/// chain of IK solutions warm-started from `q_start` with the tool inside its tilt cone and every
/// link above the table; the timeline is slowed down uniformly where the joint velocity limits
/// need it, and where the arm's acceleration limits do ([`ControllerConfig::acceleration_max_rad_s2`]:
/// a timeline stretched by `s` needs `1/s^2` of the accelerations, so by the square root of their
/// ratio).
///
/// Runs outside the real-time loop (it allocates nothing, but costs one IK solve per sample).
///
/// # Errors
/// The first [`RejectReason`] found.
pub fn check_trajectory(
    ik: &IkSolver,
    cfg: &ControllerConfig,
    trajectory: Trajectory,
    q_start: &JointVec,
) -> Result<CheckedTrajectory, RejectReason> {
    let kin = ik.kinematics();
    let interp = Interpolator::new(trajectory);
    let start = kin.pusher_position(q_start);
    let first = interp.sample(0.0).position_m;
    let distance_m = (first - start).norm();
    if !within(distance_m, cfg.safety.start_tolerance_m) {
        return Err(RejectReason::StartTooFar {
            distance_m,
            tolerance_m: cfg.safety.start_tolerance_m,
        });
    }
    let min_z_m = min_pusher_z(ik, &cfg.safety);
    // PCHIP is shape-preserving: on each segment z stays between its two waypoints' heights, so
    // the waypoints bound the whole path from below (samples alone can step over a short dip).
    for w in trajectory.waypoints() {
        if w.z_m < min_z_m {
            return Err(RejectReason::BelowTable {
                t_s: w.t_s,
                z_m: w.z_m,
                min_z_m,
            });
        }
    }
    let limits = kin.limits();
    let duration = interp.duration_s();
    let waypoints = trajectory.waypoints();
    let mut q = *q_start;
    let mut peak_ratio = 0.0f64;
    // The feed-forward joint velocity at the previous sample (from rest).
    let mut qd_prev = JointVec::zeros();
    let mut peak_acc = 0.0f64;
    let mut peak_acc_ratio = 0.0f64;
    let mut max_tilt = 0.0f64;
    let mut min_link_z = f64::INFINITY;
    let mut t_prev = 0.0;
    // Every check_step_s within each segment and at every waypoint (a waypoint between two grid
    // samples would otherwise never be solved for).
    let mut seg = 0;
    let mut t_next = 0.0f64;
    loop {
        let t_s = t_next;
        while seg + 1 < waypoints.len() && waypoints[seg + 1].t_s <= t_s {
            seg += 1;
        }
        t_next = match waypoints.get(seg + 1) {
            // No sliver of a step just before a waypoint: the grid point is skipped for it.
            Some(w) if t_s + 1.5 * cfg.check_step_s > w.t_s => w.t_s,
            Some(_) => t_s + cfg.check_step_s,
            None => f64::INFINITY,
        };
        let r = interp.sample(t_s);
        if r.position_m.z < min_z_m {
            return Err(RejectReason::BelowTable {
                t_s,
                z_m: r.position_m.z,
                min_z_m,
            });
        }
        let target = IkTarget {
            position_m: r.position_m,
            yaw_rad: Some(r.yaw_rad),
        };
        let sol = ik.solve_local(&target, &q, 50);
        if let Err(e) = ik.validate(&target, &sol) {
            return Err(RejectReason::Unreachable {
                t_s,
                target_m: [r.position_m.x, r.position_m.y, r.position_m.z],
                reason: ik_reason(&e),
            });
        }
        // The joints must follow both the feed-forward (J+ v) and the path the IK chain actually
        // takes, which also carries the null-space motion (tilt, limits): take the larger.
        let qd_ff = ik.joint_velocity(&sol.q, &r.velocity_m_s);
        let dt = t_s - t_prev;
        for i in 0..N_JOINTS {
            let path = if dt > 0.0 {
                (sol.q[i] - q[i]).abs() / dt
            } else {
                0.0
            };
            peak_ratio = peak_ratio.max(qd_ff[i].abs().max(path) / limits.vel_max_rad_s[i]);
        }
        if dt > 0.0 {
            // The feed-forward's change, not the IK chain's second difference: the chain's
            // solutions jitter by about 1e-4 rad, which a second difference over 5 ms turns into
            // tens of rad/s^2.
            let qd = qd_ff;
            let qdd = (qd - qd_prev) / dt;
            for i in 0..N_JOINTS {
                peak_acc = peak_acc.max(qdd[i].abs());
                if let Some(a) = &cfg.acceleration_max_rad_s2 {
                    peak_acc_ratio = peak_acc_ratio.max(qdd[i].abs() / a[i]);
                }
            }
            qd_prev = qd;
        }
        q = sol.q;
        t_prev = t_s;
        max_tilt = max_tilt.max(sol.tilt_rad);
        min_link_z = min_link_z.min(kin.lowest_point_m(&q));
        if t_s >= duration {
            break;
        }
    }
    let time_scale = (peak_ratio / cfg.velocity_margin)
        .max((peak_acc_ratio / cfg.acceleration_margin).sqrt())
        .max(1.0);
    let interpolator = interp.with_time_scale(time_scale);
    Ok(CheckedTrajectory {
        report: CheckReport {
            seq: trajectory.seq,
            time_scale,
            duration_s: interpolator.duration_s(),
            peak_velocity_ratio: peak_ratio,
            peak_acceleration_rad_s2: peak_acc,
            peak_acceleration_ratio: peak_acc_ratio,
            max_tilt_rad: max_tilt,
            min_link_z_m: min_link_z,
            q_end: q,
        },
        interpolator,
    })
}

/// Input of one tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepInput {
    /// Now, on the injected clock.
    pub now_ns: TimestampNs,
    /// The arm's measured state.
    pub state: ArmState,
}

/// Something that happened in a tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StepEvent {
    /// The trajectory reached its last waypoint; the arm now holds there.
    Done {
        /// Its sequence number.
        seq: u64,
    },
    /// The trajectory was stopped; the arm holds where it is.
    Aborted {
        /// Its sequence number.
        seq: u64,
        /// Why.
        reason: RejectReason,
    },
}

/// Output of one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepOutput {
    /// The command to write to the arm.
    pub command: ArmCommand,
    /// The joint reference the PD loop tracked.
    pub q_ref: JointVec,
    /// The Cartesian reference of the pusher centre, m.
    pub reference_m: Vector3<f64>,
    /// The pusher centre computed from the measured joints, m.
    pub measured_pusher_m: Vector3<f64>,
    /// Distance between the two, m.
    pub tracking_error_m: f64,
    /// Sequence number of the trajectory being tracked, if any.
    pub active_seq: Option<u64>,
    /// The PD output hit a velocity limit.
    pub clamped: bool,
    /// An event of this tick, if any.
    pub event: Option<StepEvent>,
}

impl Default for StepOutput {
    fn default() -> Self {
        Self {
            command: ArmCommand::stop(),
            q_ref: JointVec::zeros(),
            reference_m: Vector3::zeros(),
            measured_pusher_m: Vector3::zeros(),
            tracking_error_m: 0.0,
            active_seq: None,
            clamped: false,
            event: None,
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Active {
    trajectory: CheckedTrajectory,
    start_ns: TimestampNs,
}

/// The Cartesian trajectory controller: the part of the control loop that is pure computation.
///
/// With no trajectory active it holds the last reference (or, after [`Controller::reset`], the
/// measured position).
///
/// # Real-time
/// [`Controller::step`] and [`Controller::start`] allocate nothing, take no lock, make no system
/// call and read no clock: time comes in [`StepInput::now_ns`]. A test with a counting allocator
/// holds that.
#[derive(Debug, Clone)]
pub struct Controller {
    ik: IkSolver,
    cfg: ControllerConfig,
    pd: PdLoop,
    active: Option<Active>,
    q_ik: JointVec,
    hold_q: JointVec,
    hold_pusher_m: Vector3<f64>,
    min_z_m: f64,
}

impl Controller {
    /// A controller that holds `q_initial` until it is given a trajectory.
    #[must_use]
    pub fn new(ik: IkSolver, cfg: ControllerConfig, q_initial: &JointVec) -> Self {
        let pd = PdLoop::new(cfg.gains, ik.kinematics().limits().vel_max_rad_s);
        let min_z_m = min_pusher_z(&ik, &cfg.safety);
        let hold_pusher_m = ik.kinematics().pusher_position(q_initial);
        Self {
            ik,
            cfg,
            pd,
            active: None,
            q_ik: *q_initial,
            hold_q: *q_initial,
            hold_pusher_m,
            min_z_m,
        }
    }

    /// The IK solver (and through it the kinematics).
    #[must_use]
    pub fn ik(&self) -> &IkSolver {
        &self.ik
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> &ControllerConfig {
        &self.cfg
    }

    /// Drops any trajectory and holds the measured configuration.
    pub fn reset(&mut self, state: &ArmState) {
        self.active = None;
        self.hold(&state.q_rad);
    }

    fn hold(&mut self, q: &JointVec) {
        self.hold_q = *q;
        self.q_ik = *q;
        self.hold_pusher_m = self.ik.kinematics().pusher_position(q);
    }

    /// True when no trajectory is active.
    #[must_use]
    pub fn is_idle(&self) -> bool {
        self.active.is_none()
    }

    /// Starts `trajectory` now, replacing any active one (the newest trajectory wins). It must
    /// begin where the pusher is.
    ///
    /// # Errors
    /// [`RejectReason::StartTooFar`]; the controller then keeps what it was doing.
    pub fn start(
        &mut self,
        trajectory: &CheckedTrajectory,
        now_ns: TimestampNs,
        state: &ArmState,
    ) -> Result<(), RejectReason> {
        let pusher = self.ik.kinematics().pusher_position(&state.q_rad);
        let first = trajectory.interpolator.sample(0.0).position_m;
        let distance_m = (first - pusher).norm();
        if !within(distance_m, self.cfg.safety.start_tolerance_m) {
            return Err(RejectReason::StartTooFar {
                distance_m,
                tolerance_m: self.cfg.safety.start_tolerance_m,
            });
        }
        self.q_ik = state.q_rad;
        self.active = Some(Active {
            trajectory: *trajectory,
            start_ns: now_ns,
        });
        Ok(())
    }

    /// One tick: reference at `now`, IK warm-started from the last tick, PD, clamps.
    pub fn step(&mut self, input: &StepInput, out: &mut StepOutput) {
        let state = &input.state;
        out.event = None;
        let mut q_ref = self.hold_q;
        let mut qd_ref = JointVec::zeros();
        let mut reference = self.hold_pusher_m;
        out.active_seq = None;
        if let Some(active) = self.active {
            let seq = active.trajectory.report.seq;
            let interp = &active.trajectory.interpolator;
            let t_s = input.now_ns.saturating_sub(active.start_ns) as f64 * 1e-9;
            let r = interp.sample(t_s);
            let mut position = r.position_m;
            // Never below the table plus margin, whatever the trajectory says.
            position.z = position.z.max(self.min_z_m);
            let target = IkTarget {
                position_m: position,
                yaw_rad: Some(r.yaw_rad),
            };
            let sol = self
                .ik
                .solve_local(&target, &self.q_ik, self.cfg.ik_iterations_per_tick);
            if !within(sol.position_error_m, self.cfg.safety.ik_abort_error_m) {
                let reason = RejectReason::TrackingLost {
                    t_s,
                    error_m: sol.position_error_m,
                };
                self.active = None;
                self.hold(&state.q_rad);
                out.event = Some(StepEvent::Aborted { seq, reason });
                q_ref = self.hold_q;
                reference = self.hold_pusher_m;
            } else {
                self.q_ik = sol.q;
                q_ref = sol.q;
                reference = position;
                out.active_seq = Some(seq);
                if t_s >= interp.duration_s() {
                    self.active = None;
                    self.hold_q = sol.q;
                    self.hold_pusher_m = position;
                    out.event = Some(StepEvent::Done { seq });
                } else {
                    qd_ref = self.ik.joint_velocity(&sol.q, &r.velocity_m_s);
                }
            }
        }
        let (qd_cmd, clamped) = self.pd.step(&q_ref, &qd_ref, &state.q_rad, &state.qd_rad_s);
        out.command = ArmCommand::velocity(qd_cmd);
        out.q_ref = q_ref;
        out.clamped = clamped;
        out.reference_m = reference;
        out.measured_pusher_m = self.ik.kinematics().pusher_position(&state.q_rad);
        out.tracking_error_m = (out.reference_m - out.measured_pusher_m).norm();
    }
}
