//! The stack's configuration file: every tunable of the controller, the IK, the control loop,
//! its watchdog, the force estimate, the hinge detector, perception's box identification, the
//! executor and the planner in one TOML file (`--config FILE`), each key documented with its
//! unit and default.
//!
//! Every key is optional: a file holds only what it changes, and the rest keeps the defaults
//! here, which are the values the stack runs with when no file is given (the crates' defaults
//! and the runtime's own choices). What the stack takes from elsewhere is not here: the table,
//! the pusher, the boxes and the push budget come from the scenario or lab file, the seed from
//! `--seed`, the loop's period from the arm (1 kHz simulated, 250 Hz for the LWA3), the
//! real-time pacing from the command's flags; the table is the world's plane z = 0.
//!
//! A file with an unknown section or key, a value of the wrong type or a value out of its range
//! is refused with its line ([`ConfigError`]); `slp config --print-defaults` writes a complete
//! file with every key's documentation, which parses back to [`StackConfig::default`].

use serde::{Deserialize, Serialize};
use slp_control::controller::{ControllerConfig, SafetyConfig};
use slp_control::dynamics::ForceEstimatorConfig;
use slp_control::ik::IkConfig;
use slp_control::pd::PdGains;
use slp_control::runner::{Pacing, RunnerConfig, Watchdog};
use slp_hal::{JointVec, N_JOINTS};
use slp_perception::calib::MarkerConfig;
use slp_perception::hinge::HingeConfig;
use slp_perception::identify::{IdentifyConfig, Polarity, ThresholdMode};
use slp_perception::pipeline::PipelineConfig;
use slp_planner::executor::{ExecConfig, ExecTuning, PlanTuning};
use slp_planner::{EstimatorKind, RrtConfig};

/// Why a configuration file was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{origin}: {message}")]
    Read {
        /// The file.
        origin: String,
        /// The OS error.
        message: String,
    },
    /// Not TOML, or TOML of the wrong shape: an unknown section or key, a value of the wrong
    /// type.
    #[error("{origin}, line {line} (`{text}`): {message}")]
    Syntax {
        /// The file.
        origin: String,
        /// 1-based line.
        line: usize,
        /// That line (trimmed): the parser's message does not always name the key.
        text: String,
        /// The parser's message.
        message: String,
    },
    /// Values that break a rule across keys.
    #[error("{origin}, line {line}: {message}")]
    Invalid {
        /// The file.
        origin: String,
        /// 1-based line of the first key the rule names.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// A value out of its range.
    #[error("{origin}, line {line}: {key} is {value}; it must be {rule}")]
    BadValue {
        /// The file.
        origin: String,
        /// 1-based line of the value.
        line: usize,
        /// `section.key`.
        key: &'static str,
        /// The value as parsed.
        value: String,
        /// What it must be.
        rule: &'static str,
    },
}

/// The numbers in a value, for the range rules.
trait Numbers {
    fn numbers(&self) -> Vec<f64>;
}

impl Numbers for f64 {
    fn numbers(&self) -> Vec<f64> {
        vec![*self]
    }
}

impl Numbers for bool {
    fn numbers(&self) -> Vec<f64> {
        Vec::new()
    }
}

impl<const N: usize> Numbers for [f64; N] {
    fn numbers(&self) -> Vec<f64> {
        self.to_vec()
    }
}

macro_rules! integer_numbers {
    ($($t:ty),*) => {
        $(impl Numbers for $t {
            #[allow(clippy::cast_precision_loss)]
            fn numbers(&self) -> Vec<f64> {
                vec![*self as f64]
            }
        })*
    };
}
integer_numbers!(u8, u32, u64, usize);

/// A range rule: `Err(what the value must be)` when a number breaks it.
type Rule = fn(&[f64]) -> Result<(), &'static str>;

fn all(values: &[f64], ok: impl Fn(f64) -> bool, rule: &'static str) -> Result<(), &'static str> {
    if values.iter().all(|&v| v.is_finite() && ok(v)) {
        Ok(())
    } else {
        Err(rule)
    }
}

/// Finite and > 0.
fn positive(v: &[f64]) -> Result<(), &'static str> {
    all(v, |x| x > 0.0, "finite and > 0")
}

/// Finite and >= 0.
fn non_negative(v: &[f64]) -> Result<(), &'static str> {
    all(v, |x| x >= 0.0, "finite and >= 0")
}

/// In (0, 1].
fn fraction(v: &[f64]) -> Result<(), &'static str> {
    all(v, |x| x > 0.0 && x <= 1.0, "> 0 and <= 1")
}

/// In [0, 1].
fn unit_interval(v: &[f64]) -> Result<(), &'static str> {
    all(v, |x| (0.0..=1.0).contains(&x), ">= 0 and <= 1")
}

/// An integer of at least 1 (an integer type refuses negative numbers and fractions itself).
fn at_least_one(v: &[f64]) -> Result<(), &'static str> {
    all(v, |x| x >= 1.0, "at least 1")
}

/// Any value of the key's type.
fn any(_: &[f64]) -> Result<(), &'static str> {
    Ok(())
}

/// One key's documentation, for `slp config --print-defaults`.
struct KeyDoc {
    key: &'static str,
    unit: &'static str,
    doc: &'static str,
}

/// Where the file's values are: its text for line numbers, its name for messages.
struct Source<'a> {
    text: &'a str,
    origin: &'a str,
}

impl Source<'_> {
    /// 1-based line of a byte offset (clamped to the text).
    fn line_of(&self, offset: usize) -> usize {
        slp_hal::text::line_of(self.text, offset)
    }

    /// The line of `key = ...` in `[section]` (the section's line when the key is not written
    /// there; 1 without the section).
    fn line_of_key(&self, section: &str, key: &str) -> usize {
        let header = format!("[{section}]");
        let mut in_section = false;
        let mut section_line = 1;
        for (i, line) in self.text.lines().enumerate() {
            let t = line.trim();
            if t.starts_with('[') {
                in_section = t == header;
                if in_section {
                    section_line = i + 1;
                }
            } else if in_section
                && t.strip_prefix(key)
                    .is_some_and(|rest| rest.trim_start().starts_with('='))
            {
                return i + 1;
            }
        }
        section_line
    }

    /// A rule across keys of `section` that the section's consumer checks.
    fn invalid(&self, section: &'static str, e: &slp_perception::PerceptionError) -> ConfigError {
        let (line, message) = match e {
            slp_perception::PerceptionError::BadConfig { field, value, why } => (
                self.line_of_key(section, field),
                format!("{section}.{field} is {value}; it must be {why}"),
            ),
            other => (self.line_of_key(section, ""), format!("{section}: {other}")),
        };
        ConfigError::Invalid {
            origin: self.origin.to_owned(),
            line,
            message,
        }
    }

    fn check<T: Numbers + std::fmt::Debug>(
        &self,
        key: &'static str,
        value: &toml::Spanned<T>,
        rule: Rule,
    ) -> Result<(), ConfigError> {
        rule(&value.get_ref().numbers()).map_err(|rule| ConfigError::BadValue {
            origin: self.origin.to_owned(),
            line: self.line_of(value.span().start),
            key,
            value: format!("{:?}", value.get_ref()),
            rule,
        })
    }
}

/// One section of the file: its struct (every key, with its stack default), the struct that
/// parses it (every key optional, with its place in the file) and the keys' documentation.
macro_rules! section {
    (
        $(#[doc = $sdoc:literal])*
        $key:ident {
            $(
                $(#[doc = $doc:literal])*
                $field:ident: $ty:ty = $default:expr, $unit:literal, $rule:ident;
            )*
        }
    ) => {
        #[doc = concat!("The `[", stringify!($key), "]` section.")]
        pub mod $key {
            use super::*;

            $(#[doc = $sdoc])*
            ///
            /// Deserialized as written by slp (a recording's or a report's configuration, every
            /// key present); a user's file goes through [`StackConfig::parse`], which checks it.
            #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
            #[serde(default)]
            pub struct Section {
                $( $(#[doc = $doc])* pub $field: $ty, )*
            }

            impl Default for Section {
                fn default() -> Self {
                    Self { $( $field: $default, )* }
                }
            }

            #[derive(Deserialize)]
            #[serde(deny_unknown_fields)]
            pub(super) struct Raw {
                $( #[serde(default)] $field: Option<toml::Spanned<$ty>>, )*
            }

            impl Raw {
                /// Checks each key the file gives and sets it in `into`.
                pub(super) fn merge(self, into: &mut Section, src: &Source<'_>) -> Result<(), ConfigError> {
                    $(
                        if let Some(v) = self.$field {
                            src.check(concat!(stringify!($key), ".", stringify!($field)), &v, $rule)?;
                            into.$field = v.into_inner();
                        }
                    )*
                    Ok(())
                }
            }

            pub(super) const NAME: &str = stringify!($key);
            pub(super) const DOC: &str = concat!($($sdoc, "\n"),*);
            pub(super) const KEYS: &[KeyDoc] = &[
                $( KeyDoc { key: stringify!($field), unit: $unit, doc: concat!($($doc, "\n"),*) }, )*
            ];
        }
    };
}

fn ctl() -> ControllerConfig {
    ControllerConfig::default()
}
fn ik() -> IkConfig {
    IkConfig::default()
}
fn tuning() -> ExecTuning {
    ExecTuning::default()
}
fn identify() -> IdentifyConfig {
    IdentifyConfig::default()
}
fn marker() -> MarkerConfig {
    MarkerConfig::default()
}
fn rrt() -> RrtConfig {
    RrtConfig::default()
}
fn plan() -> PlanTuning {
    PlanTuning::default()
}
/// The hinge detector's defaults for the mission's camera: the noise is that of one box's pose
/// relative to another in one image, which is what the detector fits (common errors of both
/// boxes, calibration and the table's height, cancel in it). Measured on the simulated camera,
/// the revolute fits of hinged pairs leave chi^2 about 0.2 of its degrees of freedom at the
/// detector's own defaults (1 mm, 0.5 degree): a relative noise near 0.2-0.3 mm. The mission's
/// values keep a factor of about 2 over that; 6 mm of anchor sigma is then about 3 real sigmas
/// (an anchor declared is within the 1 cm the planner needs); exploratory turns of 0.25 rad
/// beside a static neighbour can line up three centres of rotation by chance (a generated
/// unhinged scenario reported one at 0.51), true hinges of the generated set scored 0.92-0.9997
/// (`docs/planner-notes.md`), hence a confidence of 0.9.
fn hinge() -> HingeConfig {
    HingeConfig {
        position_sigma_m: 0.0005,
        angle_sigma_rad: 0.25_f64.to_radians(),
        max_anchor_sigma_m: 0.006,
        min_confidence: 0.9,
        ..HingeConfig::default()
    }
}

section! {
    /// The controller of each tick (interpolation, IK, PD, safety) and the check of each
    /// trajectory before it starts.
    controller {
        /// Position gain of the PD loop per joint, base to tip: a position error of e rad adds
        /// kp * e rad/s to the velocity command.
        kp_per_s: [f64; N_JOINTS] = ctl().gains.kp_per_s.into(), "1/s", positive;
        /// Velocity gain per joint (dimensionless): small, because each module closes its own
        /// velocity loop.
        kd: [f64; N_JOINTS] = ctl().gains.kd.into(), "", non_negative;
        /// Damped-least-squares iterations per tick, warm-started from the previous tick.
        ik_iterations_per_tick: usize = ctl().ik_iterations_per_tick, "", at_least_one;
        /// Sampling step of the trajectory check (nominal timeline).
        check_step_s: f64 = ctl().check_step_s, "s", positive;
        /// The check slows a trajectory down until no joint needs more than this fraction of
        /// its velocity limit from the feed-forward alone, leaving the rest to the PD.
        velocity_margin: f64 = ctl().velocity_margin, "", fraction;
        /// ... and the fraction of the arm's acceleration limits (where it has them) a
        /// trajectory's joint path may need.
        acceleration_margin: f64 = ctl().acceleration_margin, "", fraction;
        /// The pusher's surface stays this far above the table.
        pusher_margin_m: f64 = ctl().safety.pusher_margin_m, "m", non_negative;
        /// A trajectory must start within this distance of the pusher's measured position.
        start_tolerance_m: f64 = ctl().safety.start_tolerance_m, "m", positive;
        /// A running trajectory is aborted (the arm holds) when IK misses its reference by
        /// more than this.
        ik_abort_error_m: f64 = ctl().safety.ik_abort_error_m, "m", positive;
    }
}

section! {
    /// The inverse kinematics of the controller, the trajectory check and the planner's reach
    /// (the table is the world's plane z = 0; the restarts' seed is the run's seed).
    ik {
        /// Largest angle between the tool's z axis and the world's -z.
        tilt_cone_rad: f64 = ik().tilt_cone_rad, "rad", positive;
        /// Every joint origin from joint 2 on, the flange and the stem stay this far above the
        /// table.
        link_clearance_m: f64 = ik().link_clearance_m, "m", non_negative;
        /// Radius of the base column (the URDF's base has no collision shape): a pusher centre
        /// closer than this plus its radius to the base axis, below joint 1, is inside it.
        base_column_radius_m: f64 = ik().base_column_radius_m, "m", non_negative;
        /// A solution is converged when the pusher centre is this close to the target.
        tolerance_m: f64 = ik().tolerance_m, "m", positive;
        /// Damping of the least-squares step near singularities (fades in below the
        /// manipulability threshold).
        damping: f64 = ik().damping, "m", non_negative;
        /// Manipulability sqrt(det(J J^T)) below which the damping fades in.
        manipulability_threshold: f64 = ik().manipulability_threshold, "m^3", non_negative;
        /// Iterations per start of the global solve.
        max_iterations: usize = ik().max_iterations, "", at_least_one;
        /// Seeded random restarts of the global solve when the structured starts find no
        /// valid solution.
        restarts: usize = ik().restarts, "", any;
        /// Largest joint step of the task part per iteration (2-norm).
        max_step_rad: f64 = ik().max_step_rad, "rad", positive;
        /// Null-space gain of the controller's local solve (step = gain * -gradient).
        local_null_gain: f64 = ik().local_null_gain, "", non_negative;
        /// Largest null-space step per iteration of the local solve (2-norm): at 1 kHz, 1e-3 rad
        /// is 1 rad/s of drift of the redundancy.
        local_null_step_rad: f64 = ik().local_null_step_rad, "rad", non_negative;
        /// Null-space gain of the global solve.
        global_null_gain: f64 = ik().global_null_gain, "", non_negative;
        /// Largest null-space step per iteration of the global solve.
        global_null_step_rad: f64 = ik().global_null_step_rad, "rad", non_negative;
        /// Weight of the tilt cost 1 - cos(tilt) in the null-space gradient.
        tilt_weight: f64 = ik().tilt_weight, "", non_negative;
        /// Fraction of the tool axis' horizontal part the prioritised tilt task removes per
        /// iteration (0 leaves the tilt to the gradient alone).
        tilt_task_gain: f64 = ik().tilt_task_gain, "", unit_interval;
        /// Damping of the tilt task's pseudo-inverse.
        tilt_task_damping: f64 = ik().tilt_task_damping, "", non_negative;
        /// Weight of the joint-limit cost inside the limit margin.
        limit_weight: f64 = ik().limit_weight, "", non_negative;
        /// Joints closer than this to a limit are pushed away.
        limit_margin_rad: f64 = ik().limit_margin_rad, "rad", non_negative;
        /// Weight of the table cost over the checked points below the table margin.
        table_weight: f64 = ik().table_weight, "1/m^2", non_negative;
        /// How far above the hard clearance the table cost starts.
        table_margin_m: f64 = ik().table_margin_m, "m", non_negative;
        /// Weight of the yaw preference 1 - cos(yaw - yaw_target).
        yaw_weight: f64 = ik().yaw_weight, "", non_negative;
    }
}

section! {
    /// The fixed-rate control loop (its period is the arm's).
    runner {
        /// Publish the loop's status every this many ticks (events are always published).
        status_every: u64 = 1, "ticks", at_least_one;
        /// After the last trajectory of a run the arm holds this long to settle before the loop
        /// stops.
        settle_s: f64 = 0.5, "s", non_negative;
        /// The loop stops after this long whatever happens (a safety net).
        max_run_s: f64 = 3600.0, "s", positive;
    }
}

section! {
    /// The control loop's watchdog on the arm's interface.
    watchdog {
        /// Halt when this many consecutive reads return a joint state whose stamp did not
        /// advance (0 disables).
        stale_ticks: u32 = Watchdog::default().stale_ticks, "ticks", any;
        /// Real-time pacing only: a tick's read plus write longer than this is a budget miss (0:
        /// one control period).
        hal_budget_us: u64 = Watchdog::default().hal_budget_ns / 1_000, "us", any;
        /// Real-time pacing only: halt after this many consecutive budget misses (0 disables).
        budget_misses: u32 = Watchdog::default().budget_misses, "ticks", any;
    }
}

section! {
    /// The push force from the joint torques, which the learners take the friction from.
    force {
        /// Damping of the least-squares solve (J J^T + damping^2 I) F = J tau: bounds the force
        /// an unexplained torque can produce near a singularity.
        damping_m: f64 = ForceEstimatorConfig::default().damping_m, "m", non_negative;
        /// Below this force the pusher counts as not touching.
        contact_threshold_n: f64 = 0.1, "N", non_negative;
        /// The force is not averaged for this long after contact (the impact goes into the arm's
        /// inertia first).
        impact_s: f64 = 0.1, "s", non_negative;
        /// A push's force needs at least this many joint states in contact, or the push is
        /// learned from its poses alone.
        min_contact_samples: usize = 5, "", at_least_one;
    }
}

section! {
    /// The hinge detector of the mission: when two boxes move as if joined.
    hinge {
        /// Standard deviation of one box's observed centre relative to another's, per axis.
        position_sigma_m: f64 = hinge().position_sigma_m, "m", positive;
        /// ... and of its heading.
        angle_sigma_rad: f64 = hinge().angle_sigma_rad, "rad", positive;
        /// A change of relative angle smaller than this many of its standard deviations gives
        /// no centre of rotation, and two relative angles closer than it are not distinct.
        min_rotation_sigmas: f64 = hinge().min_rotation_sigmas, "", positive;
        /// Distinct relative angles both rules need (values below 3 are taken as 3).
        min_distinct_angles: usize = hinge().min_distinct_angles, "", any;
        /// A hinge's anchor is at most this far from each box's centre.
        max_anchor_range_m: f64 = hinge().max_anchor_range_m, "m", positive;
        /// ... and at most this far outside one of the two footprints.
        max_anchor_gap_m: f64 = hinge().max_anchor_gap_m, "m", non_negative;
        /// A hinge is declared only when its anchor's standard deviation is at most this.
        max_anchor_sigma_m: f64 = hinge().max_anchor_sigma_m, "m", positive;
        /// ... only from at least this many frames with both boxes seen.
        min_frames: usize = hinge().min_frames, "", at_least_one;
        /// ... and when the revolute model is the most probable with at least this posterior.
        min_confidence: f64 = hinge().min_confidence, "", unit_interval;
        /// The paper's rule: a joint when the variance of the centres' x plus y is below this.
        paper_variance_m2: f64 = hinge().paper_variance_m2, "m^2", positive;
        /// The paper's rule needs at least this many centres.
        paper_min_centres: usize = hinge().paper_min_centres, "", at_least_one;
        /// The paper's rule takes a centre from every pair of frames, not only consecutive
        /// ones.
        all_frame_pairs: bool = hinge().all_frame_pairs, "", any;
    }
}

section! {
    /// What the perception node sees in a frame: the box identification of the paper (threshold,
    /// edges, contours, rectangles and their filters) and the calibration marker. The defaults
    /// suit the simulated camera (top faces near grey 215, side faces 125-165, the table 70): a
    /// lab camera's exposure sets its own threshold. The 3-D fit, the tracking and the split of
    /// touching boxes keep their defaults.
    perception {
        /// Grey level above which a pixel belongs to a box's top face (below it, with
        /// dark_boxes).
        threshold: u8 = match identify().threshold {
            ThresholdMode::Fixed(t) => t,
            ThresholdMode::Otsu => 180,
        }, "grey level", any;
        /// Choose the threshold of each frame by Otsu's method instead.
        otsu: bool = matches!(identify().threshold, ThresholdMode::Otsu), "", any;
        /// The boxes are darker than the table.
        dark_boxes: bool = matches!(identify().polarity, Polarity::DarkOnBright), "", any;
        /// Canny's low threshold (gradient magnitude); at most canny_high.
        canny_low: f64 = f64::from(identify().canny_low), "", positive;
        /// Canny's high threshold.
        canny_high: f64 = f64::from(identify().canny_high), "", positive;
        /// A box's contour needs more than this many points.
        min_points: usize = identify().min_points, "", any;
        /// Shortest length of a box's rectangle in the image.
        min_length_px: f64 = identify().min_length_px, "px", non_negative;
        /// Shortest breadth.
        min_breadth_px: f64 = identify().min_breadth_px, "px", non_negative;
        /// Least ratio of a contour's area to its rectangle's.
        min_area_ratio: f64 = identify().min_area_ratio, "", unit_interval;
        /// A rectangle with a corner closer than this to the image's border is rejected.
        border_margin_px: f64 = identify().border_margin_px, "px", non_negative;
        /// A rectangle this close to the pusher's marker is rejected (the arm hides it).
        arm_margin_px: f64 = identify().arm_margin_px, "px", non_negative;
        /// Locate each side to a fraction of a pixel and measure the side faces.
        refine: bool = identify().refine, "", any;
        /// How far beyond a top edge the side face's outer edge is looked for (at most 500).
        side_search_px: f64 = identify().side_search_px, "px", non_negative;
        /// Least grey difference between a side face and the table for the side to count.
        side_min_contrast: f64 = identify().side_min_contrast, "grey levels", non_negative;
        /// Pixels at or above this grey level seed the pusher's marker.
        marker_min_grey: u8 = marker().min_grey, "grey level", any;
        /// The marker's blob has at least this many seed pixels ...
        marker_min_pixels: usize = marker().min_pixels, "px", at_least_one;
        /// ... and at most this many.
        marker_max_pixels: usize = marker().max_pixels, "px", at_least_one;
    }
}

section! {
    /// The execution loop: budgets, when to replan, what is learned from.
    executor {
        /// Pushes the arm refuses (out of reach, IK) tolerated before the run gives up.
        max_refused: u32 = ExecConfig::default().max_refused, "", any;
        /// Replan when a box is farther than this from its pose in the plan's next
        /// configuration.
        replan_position_m: f64 = ExecConfig::default().replan_position_m, "m", positive;
        /// ... or its heading farther than this (modulo its symmetry).
        replan_angle_rad: f64 = ExecConfig::default().replan_angle_rad, "rad", positive;
        /// Mass guessed for every box (sets the learners' initial alpha1).
        mass_guess_kg: f64 = ExecConfig::default().mass_guess_kg, "kg", positive;
        /// When no plan is found, push toward the goal while some push is predicted to get
        /// closer; false: a "no plan" ends the run.
        toward_goal_without_plan: bool = ExecConfig::default().toward_goal_without_plan, "", any;
        /// A push whose observed end is farther from its prediction than this fraction of the
        /// pusher's travel is an outlier and is not learned from.
        outlier_travel_fraction: f64 = tuning().outlier_travel_fraction, "", positive;
        /// The travel the outlier fraction is at least taken of.
        outlier_min_travel_m: f64 = tuning().outlier_min_travel_m, "m", non_negative;
        /// ... or whose heading is this far off its prediction.
        outlier_angle_rad: f64 = tuning().outlier_angle_rad, "rad", positive;
        /// Prior standard deviation of the log friction load of each box of a hinged pair.
        pair_load_log_std: f64 = tuning().pair_load_log_std, "", positive;
        /// ... and of each box's log c.
        pair_c_log_std: f64 = tuning().pair_c_log_std, "", positive;
        /// How much farther than the replan thresholds a member of a hinged pair may be from
        /// the plan before the executor replans (a factor).
        hinged_replan_factor: f64 = tuning().hinged_replan_factor, "", positive;
        /// Looks before a missing box ends the run.
        observe_attempts: u32 = tuning().observe_attempts, "", at_least_one;
        /// A box whose sides differ by less than this fraction of the longer may be seen with
        /// its axes swapped.
        ambiguous_sides_fraction: f64 = tuning().ambiguous_sides_fraction, "", unit_interval;
        /// Margin the bend limits of a detected hinge keep between its two boxes.
        detected_bend_margin_m: f64 = tuning().detected_bend_margin_m, "m", non_negative;
        /// How far beyond the bends seen a detected pair's planned bends may go.
        seen_bend_slack_rad: f64 = tuning().seen_bend_slack_rad, "rad", non_negative;
        /// A box with another this close at the first look gets exploratory pushes before the
        /// first plan (hinge detection).
        explore_neighbour_m: f64 = tuning().explore_neighbour_m, "m", non_negative;
        /// The turn an exploratory push steers toward.
        explore_turn_rad: f64 = tuning().explore_turn_rad, "rad", non_negative;
        /// Exploratory pushes before the first plan, at most.
        explore_pushes: usize = tuning().explore_pushes, "", any;
        /// Replans in a row without a push that end the run.
        max_idle_replans: u32 = tuning().max_idle_replans, "", at_least_one;
        /// A box this close to its pose in the plan's next configuration (planner's metric)
        /// needs no push for that step.
        step_reached_m: f64 = tuning().step_reached_m, "m", non_negative;
    }
}

section! {
    /// The RRT planner over pushes, and how a plan is retried.
    planner {
        /// Expansion attempts of one search (deterministic; no wall clock).
        max_iterations: u64 = rrt().max_iterations, "", at_least_one;
        /// Probability of a greedy goal step per iteration.
        goal_bias: f64 = rrt().goal_bias, "", unit_interval;
        /// Speed of the push point along the push.
        push_speed_m_s: f64 = rrt().push_speed_m_s, "m/s", positive;
        /// The paper's constant push duration.
        push_duration_s: f64 = rrt().push_duration_s, "s", positive;
        /// w of the metric sqrt(dx^2 + dy^2 + (w dtheta)^2).
        angle_weight_m_per_rad: f64 = rrt().angle_weight_m_per_rad, "m/rad", positive;
        /// Margin between boxes, and around the pusher.
        clearance_m: f64 = rrt().clearance_m, "m", non_negative;
        /// Margin between a box and the table's edge.
        table_margin_m: f64 = rrt().table_margin_m, "m", non_negative;
        /// Each shorter push's duration as a fraction of the previous one.
        short_push_fraction: f64 = rrt().short_push_fraction, "", fraction;
        /// Durations each push is tried with (1: the paper's constant duration only; at most
        /// 4, or 3 with a long push).
        duration_levels: u32 = rrt().duration_levels, "", at_least_one;
        /// A longer push tried first, this times the push duration (1 or less: none).
        long_push_factor: f64 = rrt().long_push_factor, "", non_negative;
        /// Push offsets tried per edge, evenly spaced (1: the midpoint only).
        offsets_per_edge: u32 = rrt().offsets_per_edge, "", at_least_one;
        /// The largest offset tried, as a fraction of the half edge.
        max_offset_fraction: f64 = rrt().max_offset_fraction, "", unit_interval;
        /// The plan's goal tolerance as a fraction of the mission's.
        goal_fraction: f64 = rrt().goal_fraction, "", fraction;
        /// Largest spacing of the sampled instants of a push, of pusher travel.
        path_step_m: f64 = rrt().path_step_m, "m", positive;
        /// A face shallower than this along the push is not pushed while the box has a deeper
        /// one (0: every face is pushed).
        min_push_depth_m: f64 = rrt().min_push_depth_m, "m", non_negative;
        /// Seeds tried before a plan without hinges counts as failed, each with the whole
        /// iteration budget.
        attempts: u64 = plan().attempts, "", at_least_one;
        /// With hinges, one plan's iteration budget in multiples of max_iterations, spent in
        /// doubling restarts.
        hinged_attempts: u64 = plan().hinged_attempts, "", at_least_one;
        /// The first of those restarts' iteration budget.
        hinged_first_budget: u64 = plan().hinged_first_budget, "", at_least_one;
        /// A long plan is followed by up to this many more attempts, and the shortest is kept.
        shorter_attempts: u64 = plan().shorter_attempts, "", any;
        /// Without hinges a plan of more than this many pushes per box outside the tolerance is
        /// compared with shorter attempts.
        prefer_pushes_per_box: usize = plan().prefer_pushes_per_box, "", at_least_one;
        /// The shorter attempts' seeds start this far into the restarts' seed stream.
        shorter_seed_base: u64 = plan().shorter_seed_base, "", any;
    }
}

/// Every tunable of the stack: what `--config FILE` sets and `report.json` records as the run's
/// effective configuration. Deserialized as slp writes it (a recording's configuration); a
/// user's file goes through [`StackConfig::parse`].
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct StackConfig {
    /// `[controller]`.
    pub controller: controller::Section,
    /// `[ik]`.
    pub ik: ik::Section,
    /// `[runner]`.
    pub runner: runner::Section,
    /// `[watchdog]`.
    pub watchdog: watchdog::Section,
    /// `[force]`.
    pub force: force::Section,
    /// `[hinge]`.
    pub hinge: hinge::Section,
    /// `[perception]`.
    pub perception: perception::Section,
    /// `[executor]`.
    pub executor: executor::Section,
    /// `[planner]`.
    pub planner: planner::Section,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawStack {
    controller: Option<controller::Raw>,
    ik: Option<ik::Raw>,
    runner: Option<runner::Raw>,
    watchdog: Option<watchdog::Raw>,
    force: Option<force::Raw>,
    hinge: Option<hinge::Raw>,
    perception: Option<perception::Raw>,
    executor: Option<executor::Raw>,
    planner: Option<planner::Raw>,
}

impl StackConfig {
    /// Parses a configuration file's text; `origin` names it in errors.
    ///
    /// # Errors
    /// [`ConfigError::Syntax`] for text that is not TOML, an unknown section or key or a value
    /// of the wrong type; [`ConfigError::BadValue`] for a value out of its range. Both carry the
    /// line.
    pub fn parse(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let src = Source { text, origin };
        let raw: RawStack = toml::from_str(text).map_err(|e| {
            let line = e.span().map_or(1, |s| src.line_of(s.start));
            ConfigError::Syntax {
                origin: origin.to_owned(),
                line,
                text: text.lines().nth(line - 1).unwrap_or("").trim().to_owned(),
                message: e.message().trim().to_owned(),
            }
        })?;
        let mut cfg = Self::default();
        macro_rules! merge {
            ($($s:ident),*) => {
                $(if let Some(r) = raw.$s {
                    r.merge(&mut cfg.$s, &src)?;
                })*
            };
        }
        merge!(
            controller, ik, runner, watchdog, force, hinge, perception, executor, planner
        );
        // The identification's rules across keys (canny_low <= canny_high, the marker's pixel
        // range), at the line of the first key they name.
        if let Err(e) = cfg.pipeline_config().identify.validate() {
            return Err(src.invalid("perception", &e));
        }
        if cfg.perception.marker_min_pixels > cfg.perception.marker_max_pixels {
            return Err(ConfigError::BadValue {
                origin: origin.to_owned(),
                line: src.line_of_key("perception", "marker_min_pixels"),
                key: "perception.marker_min_pixels",
                value: cfg.perception.marker_min_pixels.to_string(),
                rule: "at most perception.marker_max_pixels",
            });
        }
        Ok(cfg)
    }

    /// Reads and parses a configuration file.
    ///
    /// # Errors
    /// [`ConfigError::Read`] when it cannot be read; otherwise as [`StackConfig::parse`].
    pub fn load(path: &std::path::Path) -> Result<Self, ConfigError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError::Read {
            origin: origin.clone(),
            message: e.to_string(),
        })?;
        Self::parse(&text, &origin)
    }

    /// A complete configuration file of the defaults, every key with its documentation and
    /// unit: what `slp config --print-defaults` writes. It parses back to
    /// [`StackConfig::default`].
    #[must_use]
    pub fn defaults_toml() -> String {
        let d = Self::default();
        let mut out = String::from(
            "# slp's stack configuration, every key at its default (`slp config --print-defaults`).\n\
             # Give it with `--config FILE` to `slp run`, `track`, `node ...`, `learn` and `survey`.\n\
             # Every key is optional: keep only what you change.\n",
        );
        let sections: [(&str, &str, &[KeyDoc], toml::Table); 9] = [
            (
                controller::NAME,
                controller::DOC,
                controller::KEYS,
                table(&d.controller),
            ),
            (ik::NAME, ik::DOC, ik::KEYS, table(&d.ik)),
            (runner::NAME, runner::DOC, runner::KEYS, table(&d.runner)),
            (
                watchdog::NAME,
                watchdog::DOC,
                watchdog::KEYS,
                table(&d.watchdog),
            ),
            (force::NAME, force::DOC, force::KEYS, table(&d.force)),
            (hinge::NAME, hinge::DOC, hinge::KEYS, table(&d.hinge)),
            (
                perception::NAME,
                perception::DOC,
                perception::KEYS,
                table(&d.perception),
            ),
            (
                executor::NAME,
                executor::DOC,
                executor::KEYS,
                table(&d.executor),
            ),
            (
                planner::NAME,
                planner::DOC,
                planner::KEYS,
                table(&d.planner),
            ),
        ];
        for (name, doc, keys, values) in sections {
            out.push('\n');
            push_comment(&mut out, doc);
            out.push_str(&format!("[{name}]\n"));
            for k in keys {
                push_comment(&mut out, k.doc);
                if !k.unit.is_empty() {
                    out.push_str(&format!("# Unit: {}.\n", k.unit));
                }
                let value = values
                    .get(k.key)
                    .map_or_else(String::new, ToString::to_string);
                out.push_str(&format!("{} = {value}\n", k.key));
            }
        }
        out
    }

    /// The controller's settings, with the arm's acceleration limits (where it has them).
    #[must_use]
    pub fn controller_config(&self, acceleration_max_rad_s2: Option<JointVec>) -> ControllerConfig {
        let c = &self.controller;
        ControllerConfig {
            gains: PdGains {
                kp_per_s: JointVec::from(c.kp_per_s),
                kd: JointVec::from(c.kd),
            },
            ik_iterations_per_tick: c.ik_iterations_per_tick,
            safety: SafetyConfig {
                table_z_m: SafetyConfig::default().table_z_m,
                pusher_margin_m: c.pusher_margin_m,
                start_tolerance_m: c.start_tolerance_m,
                ik_abort_error_m: c.ik_abort_error_m,
            },
            check_step_s: c.check_step_s,
            velocity_margin: c.velocity_margin,
            acceleration_max_rad_s2,
            acceleration_margin: c.acceleration_margin,
        }
    }

    /// The IK's settings, its restarts seeded with `seed`.
    #[must_use]
    pub fn ik_config(&self, seed: u64) -> IkConfig {
        let k = &self.ik;
        IkConfig {
            tilt_cone_rad: k.tilt_cone_rad,
            table_z_m: IkConfig::default().table_z_m,
            link_clearance_m: k.link_clearance_m,
            base_column_radius_m: k.base_column_radius_m,
            tolerance_m: k.tolerance_m,
            damping: k.damping,
            manipulability_threshold: k.manipulability_threshold,
            max_iterations: k.max_iterations,
            restarts: k.restarts,
            seed,
            max_step_rad: k.max_step_rad,
            local_null_gain: k.local_null_gain,
            local_null_step_rad: k.local_null_step_rad,
            global_null_gain: k.global_null_gain,
            global_null_step_rad: k.global_null_step_rad,
            tilt_weight: k.tilt_weight,
            tilt_task_gain: k.tilt_task_gain,
            tilt_task_damping: k.tilt_task_damping,
            limit_weight: k.limit_weight,
            limit_margin_rad: k.limit_margin_rad,
            table_weight: k.table_weight,
            table_margin_m: k.table_margin_m,
            yaw_weight: k.yaw_weight,
        }
    }

    /// The control loop's settings for an arm of period `period_ns`.
    #[must_use]
    pub fn runner_config(&self, pacing: Pacing, period_ns: u64) -> RunnerConfig {
        let ticks = |s: f64| {
            // The seconds are checked finite and >= 0; the cast saturates at u64::MAX.
            #[allow(
                clippy::cast_possible_truncation,
                clippy::cast_sign_loss,
                clippy::cast_precision_loss
            )]
            let t = (s * 1e9 / period_ns.max(1) as f64).round() as u64;
            t
        };
        RunnerConfig {
            pacing,
            period_ns,
            status_every: self.runner.status_every,
            max_ticks: ticks(self.runner.max_run_s).max(1),
            settle_ticks: ticks(self.runner.settle_s),
        }
    }

    /// The control loop's watchdog.
    #[must_use]
    pub fn watchdog(&self) -> Watchdog {
        Watchdog {
            stale_ticks: self.watchdog.stale_ticks,
            hal_budget_ns: self.watchdog.hal_budget_us.saturating_mul(1_000),
            budget_misses: self.watchdog.budget_misses,
        }
    }

    /// The force estimator's settings.
    #[must_use]
    pub fn force_estimator_config(&self) -> ForceEstimatorConfig {
        ForceEstimatorConfig {
            damping_m: self.force.damping_m,
        }
    }

    /// The hinge detector's settings.
    #[must_use]
    pub fn hinge_config(&self) -> HingeConfig {
        let h = &self.hinge;
        HingeConfig {
            position_sigma_m: h.position_sigma_m,
            angle_sigma_rad: h.angle_sigma_rad,
            min_rotation_sigmas: h.min_rotation_sigmas,
            min_distinct_angles: h.min_distinct_angles,
            max_anchor_range_m: h.max_anchor_range_m,
            max_anchor_gap_m: h.max_anchor_gap_m,
            max_anchor_sigma_m: h.max_anchor_sigma_m,
            min_frames: h.min_frames,
            min_confidence: h.min_confidence,
            paper_variance_m2: h.paper_variance_m2,
            paper_min_centres: h.paper_min_centres,
            all_frame_pairs: h.all_frame_pairs,
        }
    }

    /// The perception pipeline's settings: `[perception]` over the pipeline's defaults.
    #[must_use]
    pub fn pipeline_config(&self) -> PipelineConfig {
        let p = &self.perception;
        let marker = MarkerConfig {
            min_grey: p.marker_min_grey,
            min_pixels: p.marker_min_pixels,
            max_pixels: p.marker_max_pixels,
        };
        // The file's Canny thresholds are checked finite and positive; f32 holds them.
        #[allow(clippy::cast_possible_truncation)]
        let (canny_low, canny_high) = (p.canny_low as f32, p.canny_high as f32);
        let identify = IdentifyConfig {
            polarity: if p.dark_boxes {
                Polarity::DarkOnBright
            } else {
                Polarity::BrightOnDark
            },
            threshold: if p.otsu {
                ThresholdMode::Otsu
            } else {
                ThresholdMode::Fixed(p.threshold)
            },
            canny_low,
            canny_high,
            min_points: p.min_points,
            min_length_px: p.min_length_px,
            min_breadth_px: p.min_breadth_px,
            min_area_ratio: p.min_area_ratio,
            border_margin_px: p.border_margin_px,
            arm_margin_px: p.arm_margin_px,
            marker: identify().marker.map(|_| marker),
            refine: p.refine,
            side_search_px: p.side_search_px,
            side_min_contrast: p.side_min_contrast,
            blob_windows: identify().blob_windows,
        };
        PipelineConfig {
            identify,
            marker,
            ..PipelineConfig::default()
        }
    }

    /// The executor's settings, its planner seeded with `seed`, each box learned with
    /// `estimator`. The push budget is not a tunable of the stack but the scenario's (`[limits]
    /// max_pushes`, which the mission sets): here the executor's default.
    #[must_use]
    pub fn exec_config(&self, seed: u64, estimator: EstimatorKind) -> ExecConfig {
        let e = &self.executor;
        let p = &self.planner;
        ExecConfig {
            max_pushes: ExecConfig::default().max_pushes,
            replan_position_m: e.replan_position_m,
            replan_angle_rad: e.replan_angle_rad,
            rrt: RrtConfig {
                seed,
                max_iterations: p.max_iterations,
                goal_bias: p.goal_bias,
                push_speed_m_s: p.push_speed_m_s,
                push_duration_s: p.push_duration_s,
                angle_weight_m_per_rad: p.angle_weight_m_per_rad,
                clearance_m: p.clearance_m,
                table_margin_m: p.table_margin_m,
                short_push_fraction: p.short_push_fraction,
                duration_levels: p.duration_levels,
                long_push_factor: p.long_push_factor,
                offsets_per_edge: p.offsets_per_edge,
                max_offset_fraction: p.max_offset_fraction,
                goal_fraction: p.goal_fraction,
                path_step_m: p.path_step_m,
                min_push_depth_m: p.min_push_depth_m,
            },
            estimator,
            mass_guess_kg: e.mass_guess_kg,
            max_refused: e.max_refused,
            toward_goal_without_plan: e.toward_goal_without_plan,
            tuning: ExecTuning {
                outlier_travel_fraction: e.outlier_travel_fraction,
                outlier_min_travel_m: e.outlier_min_travel_m,
                outlier_angle_rad: e.outlier_angle_rad,
                pair_load_log_std: e.pair_load_log_std,
                pair_c_log_std: e.pair_c_log_std,
                hinged_replan_factor: e.hinged_replan_factor,
                observe_attempts: e.observe_attempts,
                ambiguous_sides_fraction: e.ambiguous_sides_fraction,
                detected_bend_margin_m: e.detected_bend_margin_m,
                seen_bend_slack_rad: e.seen_bend_slack_rad,
                explore_neighbour_m: e.explore_neighbour_m,
                explore_turn_rad: e.explore_turn_rad,
                explore_pushes: e.explore_pushes,
                max_idle_replans: e.max_idle_replans,
                step_reached_m: e.step_reached_m,
                plan: PlanTuning {
                    attempts: p.attempts,
                    hinged_attempts: p.hinged_attempts,
                    hinged_first_budget: p.hinged_first_budget,
                    shorter_attempts: p.shorter_attempts,
                    prefer_pushes_per_box: p.prefer_pushes_per_box,
                    shorter_seed_base: p.shorter_seed_base,
                },
            },
        }
    }
}

/// A section's values by key (a section always serializes to a table).
fn table<T: Serialize>(section: &T) -> toml::Table {
    toml::Table::try_from(section).unwrap_or_default()
}

/// `text` as `#` comment lines (its lines trimmed; none for an empty text).
fn push_comment(out: &mut String, text: &str) {
    for line in text.lines() {
        out.push_str("# ");
        out.push_str(line.trim());
        out.push('\n');
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_printed_defaults_parse_back_to_the_defaults() {
        let text = StackConfig::defaults_toml();
        let parsed = StackConfig::parse(&text, "defaults.toml").expect("the defaults parse");
        assert_eq!(parsed, StackConfig::default());
        // Every key of every section is in it.
        for keys in [
            controller::KEYS,
            ik::KEYS,
            runner::KEYS,
            watchdog::KEYS,
            force::KEYS,
            hinge::KEYS,
            perception::KEYS,
            executor::KEYS,
            planner::KEYS,
        ] {
            for k in keys {
                assert!(
                    text.lines()
                        .any(|l| l.starts_with(&format!("{} = ", k.key))),
                    "{} missing from\n{text}",
                    k.key
                );
            }
        }
    }

    #[test]
    fn the_defaults_are_what_the_stack_ran_with_before_the_file() {
        let d = StackConfig::default();
        let mut ctl = ControllerConfig::default();
        assert_eq!(d.controller_config(None), ctl);
        ctl.acceleration_max_rad_s2 = Some(JointVec::repeat(2.0));
        assert_eq!(d.controller_config(ctl.acceleration_max_rad_s2), ctl);
        let ik = IkConfig {
            seed: 9,
            ..IkConfig::default()
        };
        assert_eq!(format!("{:?}", d.ik_config(9)), format!("{ik:?}"));
        let mut exec = ExecConfig::default();
        exec.rrt.seed = 4;
        exec.estimator = EstimatorKind::Paper;
        assert_eq!(d.exec_config(4, EstimatorKind::Paper), exec);
        assert_eq!(d.watchdog(), Watchdog::default());
        assert_eq!(d.force_estimator_config(), ForceEstimatorConfig::default());
        assert_eq!(d.pipeline_config(), PipelineConfig::default());
        let r = d.runner_config(Pacing::Lockstep, 1_000_000);
        assert_eq!(
            (r.status_every, r.settle_ticks, r.max_ticks),
            (1, 500, 3_600_000)
        );
    }

    #[test]
    fn a_key_set_in_the_file_changes_only_that_value() {
        let cfg = StackConfig::parse(
            "[controller]\nkp_per_s = [30.0, 30.0, 30.0, 30.0, 30.0, 30.0, 20.0]\n\n[executor]\nmax_refused = 7\n",
            "x.toml",
        )
        .expect("parses");
        let mut want = StackConfig::default();
        want.controller.kp_per_s = [30.0, 30.0, 30.0, 30.0, 30.0, 30.0, 20.0];
        want.executor.max_refused = 7;
        assert_eq!(cfg, want);
        assert_eq!(cfg.controller_config(None).gains.kp_per_s[6], 20.0);
        assert_eq!(cfg.exec_config(1, EstimatorKind::Rls).max_refused, 7);
    }

    fn refused(text: &str) -> String {
        StackConfig::parse(text, "bad.toml")
            .expect_err("refused")
            .to_string()
    }

    #[test]
    fn bad_files_are_refused_with_their_line() {
        let cases: &[(&str, &str)] = &[
            (
                "[executor]\nobserve_attempts = 0\n",
                "bad.toml, line 2: executor.observe_attempts is 0; it must be at least 1",
            ),
            (
                "\n[controller]\nkd = [0.1, 0.1, 0.1, -0.1, 0.1, 0.1, 0.1]\n",
                "bad.toml, line 3: controller.kd is [0.1, 0.1, 0.1, -0.1, 0.1, 0.1, 0.1]; it must be finite and >= 0",
            ),
            (
                "[ik]\ndamping = nan\n",
                "bad.toml, line 2: ik.damping is NaN; it must be finite and >= 0",
            ),
            (
                "[planner]\ngoal_bias = 1.5\n",
                "bad.toml, line 2: planner.goal_bias is 1.5; it must be >= 0 and <= 1",
            ),
            (
                "[runner]\nsettle_s = inf\n",
                "bad.toml, line 2: runner.settle_s is inf; it must be finite and >= 0",
            ),
        ];
        for (text, want) in cases {
            assert_eq!(refused(text), *want, "for {text:?}");
        }
        // Rules across keys, at the line of the key they name.
        let across: &[(&str, &str)] = &[
            (
                "[perception]\ncanny_high = 40.0\ncanny_low = 60.0\n",
                "bad.toml, line 3: perception.canny_low is 60; it must be 0 < canny_low <= canny_high",
            ),
            (
                "[perception]\nmarker_max_pixels = 3\n",
                "bad.toml, line 1: perception.marker_min_pixels is 4; it must be at most perception.marker_max_pixels",
            ),
            (
                "[perception]\nside_search_px = 900.0\n",
                "bad.toml, line 2: perception.side_search_px is 900; it must be at most 500",
            ),
        ];
        for (text, want) in across {
            assert_eq!(refused(text), *want, "for {text:?}");
        }
        assert!(refused("[perception]\nthreshold = 300\n").contains("line 2 (`threshold = 300`)"));
        let shaped: &[(&str, &str, &str)] = &[
            (
                "[controler]\nkd = 1\n",
                "bad.toml, line 1 (`[controler]`): ",
                "unknown field `controler`",
            ),
            (
                "[executor]\n\nmax_push = 3\n",
                "bad.toml, line 3 (`max_push = 3`): ",
                "unknown field `max_push`",
            ),
            (
                "[watchdog]\nstale_ticks = -1\n",
                "bad.toml, line 2 (`stale_ticks = -1`): ",
                "u32",
            ),
            (
                "[controller]\nkp_per_s = [1.0, 2.0]\n",
                "bad.toml, line 2 (`kp_per_s = [1.0, 2.0]`): ",
                "7",
            ),
            (
                "[hinge]\nall_frame_pairs = \"yes\"\n",
                "bad.toml, line 2 (`all_frame_pairs = \"yes\"`): ",
                "bool",
            ),
            ("[force\n", "bad.toml, line 1 (`[force`): ", ""),
        ];
        for (text, at, mentions) in shaped {
            let e = refused(text);
            assert!(e.starts_with(at) && e.contains(mentions), "{text:?}: {e}");
        }
    }

    #[test]
    fn an_unreadable_file_names_itself() {
        let e = StackConfig::load(std::path::Path::new("/nonexistent/slp.toml"))
            .expect_err("no such file")
            .to_string();
        assert!(e.starts_with("/nonexistent/slp.toml: "), "{e}");
    }
}
