//! Scenario files: what the simulated world holds and what the robot must achieve.
//!
//! The format is specified in `docs/scenario-format.md`; this module parses it (TOML), fills in
//! the documented defaults and validates it. Every error names the scenario (file path or
//! name), the offending field (`box[1].friction`) and, when the scenario came from text, the
//! 1-based line of the offending value.
//!
//! The robot's side of the stack must not read the "truth" fields (mass, friction, hinges, the
//! boxes' `support`): only the simulator and the reports do. It reads a [`LabScenario`], which
//! has none of them: a lab file (a scenario file whose boxes may leave out `start`, `mass` and
//! `friction`), or the lab view of a scenario ([`Scenario::lab`]).
//!
//! # Extensions
//! Beyond the format, a `[[box]]` may have the key `support` (optional, default `"uniform"`):
//! the layout of the points it stands on, [`SupportKind`]. The project README's "Scenario-format
//! extensions" describes it.
//!
//! # Frames
//! Every position is in the world frame (= robot base frame), metres; angles are radians about
//! world z. A box's body x axis runs along its length, body y along its breadth.
//!
//! ```
//! use slp_sim::scenario::Scenario;
//!
//! let s = Scenario::from_toml_str(
//!     r#"
//!     [table]
//!     center = [0.45, 0.0]
//!     size = [0.50, 0.70]
//!
//!     [[box]]
//!     size = [0.10, 0.06, 0.05]
//!     mass = 0.4
//!     friction = 0.35
//!     start = [0.45, 0.0, 0.0]
//!     goal = [0.55, 0.05, 0.3]
//!     "#,
//!     "doc-example",
//! )?;
//! assert_eq!(s.name, "doc-example");
//! assert_eq!(s.camera.resolution, [640, 480]);
//!
//! let text = "[table]\ncenter = [0.45, 0.0]\nsize = [0.5, 0.7]\n\
//!             [[box]]\nsize = [0.1, 0.06, 0.05]\nmass = 0.4\nfriction = 2.5\n\
//!             start = [0.45, 0.0, 0.0]\ngoal = [0.55, 0.05, 0.3]\n";
//! let err = Scenario::from_toml_str(text, "bad").unwrap_err();
//! assert_eq!(err.field(), Some("box[0].friction"));
//! assert_eq!(err.line(), Some(7));
//! assert_eq!(
//!     err.to_string(),
//!     "bad, line 7: `box[0].friction` = 2.5 is outside (0, 2]"
//! );
//! # Ok::<(), slp_sim::scenario::ScenarioError>(())
//! ```

use slp_hal::text::line_of;
use std::collections::HashMap;
use std::ops::Range;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize, Serializer};
use slp_hal::PlanarPose;
use toml::Spanned;

pub use crate::support::SupportKind;

/// Geometric slack, metres: touching footprints do not overlap, a footprint touching the table
/// edge is on the table, an anchor on a footprint's edge is inside it.
const GEOMETRY_EPS_M: f64 = 1e-9;

/// How far apart the two images of a hinge anchor may land at the goal poses, metres.
pub const HINGE_GOAL_TOLERANCE_M: f64 = 0.002;

/// The built-in scenarios, embedded at compile time from `assets/scenarios/`.
const BUILTINS: [(&str, &str); 4] = [
    (
        "three-boxes",
        include_str!("../../assets/scenarios/three-boxes.toml"),
    ),
    (
        "one-box",
        include_str!("../../assets/scenarios/one-box.toml"),
    ),
    (
        "hinged-pair",
        include_str!("../../assets/scenarios/hinged-pair.toml"),
    ),
    (
        "hinged-chain",
        include_str!("../../assets/scenarios/hinged-chain.toml"),
    ),
];

const BUILTIN_NAMES: [&str; 4] = [BUILTINS[0].0, BUILTINS[1].0, BUILTINS[2].0, BUILTINS[3].0];

// ---------------------------------------------------------------------------------------------
// The validated scenario
// ---------------------------------------------------------------------------------------------

/// A validated scenario. Build one with [`Scenario::load`], [`Scenario::from_toml_str`],
/// [`Scenario::builtin`] or [`Scenario::resolve`]; all of them validate.
///
/// `Serialize` writes the file format back (TOML keys, poses as `[x, y, theta]`), so
/// `toml::to_string(&scenario)` is itself a valid scenario file, and reports can embed the
/// scenario as JSON.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Scenario {
    /// Key `name`; default: the file stem (or the name passed to [`Scenario::from_toml_str`]).
    pub name: String,
    /// Key `seed`; default 0. Same seed and same file give the same run, bit for bit, in
    /// lockstep mode.
    pub seed: u64,
    /// Section `[table]` (required): the area objects may use.
    pub table: TableSpec,
    /// Section `[camera]` (optional; see [`CameraSpec`] for the defaults).
    pub camera: CameraSpec,
    /// Section `[pusher]` (optional; see [`PusherSpec`]).
    pub pusher: PusherSpec,
    /// Sections `[[box]]` (at least one): box `i` is the `i`-th `[[box]]` in the file.
    #[serde(rename = "box")]
    pub boxes: Vec<BoxSpec>,
    /// Sections `[[hinge]]` (optional, default none).
    #[serde(rename = "hinge", skip_serializing_if = "Vec::is_empty")]
    pub hinges: Vec<HingeSpec>,
    /// Section `[goal_tolerance]` (optional; see [`GoalTolerance`]).
    pub goal_tolerance: GoalTolerance,
    /// Section `[limits]` (optional; see [`RunLimits`]).
    pub limits: RunLimits,
}

/// `[table]`: the rectangle, world frame, that every box footprint must stay inside at its start
/// and goal poses. Both keys are required.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TableSpec {
    /// Key `center`: x, y of the rectangle's centre, metres.
    pub center: [f64; 2],
    /// Key `size`: x, y extent, metres; both positive.
    pub size: [f64; 2],
}

impl TableSpec {
    /// The rectangle as `[x_min, y_min, x_max, y_max]`, metres.
    #[must_use]
    pub fn bounds(&self) -> [f64; 4] {
        [
            self.center[0] - 0.5 * self.size[0],
            self.center[1] - 0.5 * self.size[1],
            self.center[0] + 0.5 * self.size[0],
            self.center[1] + 0.5 * self.size[1],
        ]
    }
}

/// `[camera]`: an overhead pinhole camera over the table centre. The section and each of its keys
/// are optional; the defaults give an ideal 640 x 480 camera 1.2 m above the table.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CameraSpec {
    /// Key `height`: metres above the table top; positive. Default 1.2.
    #[serde(rename = "height")]
    pub height_m: f64,
    /// Key `resolution`: width, height in pixels; both positive. Default `[640, 480]`.
    pub resolution: [u32; 2],
    /// Key `fov_deg`: horizontal field of view, degrees, in (0, 180). Default 60.
    pub fov_deg: f64,
    /// Key `noise_std`: standard deviation of additive pixel noise, grey levels; not negative.
    /// Default 0.
    pub noise_std: f64,
    /// Key `tilt_deg`: tilt of the optical axis away from straight down, degrees, in (-90, 90).
    /// Default 0.
    pub tilt_deg: f64,
    /// Key `lighting_gradient`: brightness falloff across the image, as a fraction of the
    /// brightness, in [0, 1]. Default 0 (uniform lighting).
    pub lighting_gradient: f64,
    /// Key `blur_px`: Gaussian blur radius (standard deviation), pixels; not negative. Default 0.
    pub blur_px: f64,
}

impl Default for CameraSpec {
    fn default() -> Self {
        Self {
            height_m: 1.2,
            resolution: [640, 480],
            fov_deg: 60.0,
            noise_std: 0.0,
            tilt_deg: 0.0,
            lighting_gradient: 0.0,
            blur_px: 0.0,
        }
    }
}

/// `[pusher]`: the spherical end-effector. Optional.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PusherSpec {
    /// Key `radius`: metres; positive. Default 0.015.
    #[serde(rename = "radius")]
    pub radius_m: f64,
}

impl Default for PusherSpec {
    fn default() -> Self {
        Self { radius_m: 0.015 }
    }
}

/// `[[box]]`: one cuboid object. Every key is required but `support`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BoxSpec {
    /// Key `size`: length (body x), breadth (body y), height, metres; all positive.
    #[serde(rename = "size")]
    pub size_m: [f64; 3],
    /// Key `mass`: kg; positive (truth).
    #[serde(rename = "mass")]
    pub mass_kg: f64,
    /// Key `friction`: Coulomb coefficient box-table, in (0, 2] (truth).
    pub friction: f64,
    /// Key `start`: `[x, y, theta]`, world frame.
    #[serde(serialize_with = "serialize_pose")]
    pub start: PlanarPose,
    /// Key `goal`: `[x, y, theta]`, world frame.
    #[serde(serialize_with = "serialize_pose")]
    pub goal: PlanarPose,
    /// Key `support` (slp's extension of the format; optional): how the box's weight is spread
    /// over its bottom face, `"uniform"` (default), `"corners"`, `"ring"` or `"random:SEED"`
    /// (truth). See [`SupportKind`]. Left out when written back if uniform.
    #[serde(skip_serializing_if = "SupportKind::is_uniform")]
    pub support: SupportKind,
}

impl BoxSpec {
    /// The four corners of the box's footprint at `pose`, world frame, counter-clockwise,
    /// starting at body `(+l/2, +b/2)`.
    #[must_use]
    pub fn footprint_corners(&self, pose: &PlanarPose) -> [[f64; 2]; 4] {
        corners(self.size_m, pose)
    }

    /// True when the world point lies inside the footprint at `pose` (edges included, within
    /// 1e-9 m).
    #[must_use]
    pub fn footprint_contains(&self, pose: &PlanarPose, p_world: [f64; 2]) -> bool {
        contains(self.size_m, pose, p_world)
    }
}

/// The corners of a footprint of `size_m` at `pose`; see [`BoxSpec::footprint_corners`].
fn corners(size_m: [f64; 3], pose: &PlanarPose) -> [[f64; 2]; 4] {
    let hl = 0.5 * size_m[0];
    let hb = 0.5 * size_m[1];
    [[hl, hb], [-hl, hb], [-hl, -hb], [hl, -hb]].map(|p| pose.transform_point(p))
}

/// See [`BoxSpec::footprint_contains`].
fn contains(size_m: [f64; 3], pose: &PlanarPose, p_world: [f64; 2]) -> bool {
    let p = pose.inverse_transform_point(p_world);
    p[0].abs() <= 0.5 * size_m[0] + GEOMETRY_EPS_M && p[1].abs() <= 0.5 * size_m[1] + GEOMETRY_EPS_M
}

/// `[[hinge]]`: a revolute joint about the vertical axis between two boxes (truth). Both keys are
/// required.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct HingeSpec {
    /// Key `boxes`: the ids (file order) of the two boxes; distinct and existing.
    pub boxes: [usize; 2],
    /// Key `anchor`: x, y of the joint axis in the world frame at the start poses, metres; inside
    /// the union of the two start footprints.
    #[serde(rename = "anchor")]
    pub anchor_m: [f64; 2],
}

/// `[goal_tolerance]`: when a box counts as at its goal. Optional.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct GoalTolerance {
    /// Key `position`: metres; positive. Default 0.01.
    #[serde(rename = "position")]
    pub position_m: f64,
    /// Key `angle`: radians; positive. Default 0.087 (5 degrees).
    #[serde(rename = "angle")]
    pub angle_rad: f64,
}

impl Default for GoalTolerance {
    fn default() -> Self {
        Self {
            position_m: 0.01,
            angle_rad: 0.087,
        }
    }
}

/// `[limits]`: when a run gives up. Optional.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RunLimits {
    /// Key `max_pushes`: pushes over all boxes before the run counts as failed; at least 1.
    /// Default 60.
    pub max_pushes: u32,
}

impl Default for RunLimits {
    fn default() -> Self {
        Self { max_pushes: 60 }
    }
}

/// What a lab knows of a table: a scenario without the simulator's truth. Built from a lab file
/// ([`LabScenario::load`], [`LabScenario::from_toml_str`], [`LabScenario::resolve`]) or from a
/// scenario ([`Scenario::lab`]).
///
/// A lab file is a scenario file in which each box's `start`, `mass` and `friction` may be left
/// out (only a simulator needs them); every other key, default and rule is the scenario
/// format's, and a `[[hinge]]` needs the starts of its boxes. Every scenario file is a lab
/// file. The mission's side of the stack reads only this: masses, frictions, supports and
/// hinges are not in it (hinges are learned), and a box's `start` is only the rough position
/// and body axes a user may give.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LabScenario {
    /// As [`Scenario::name`].
    pub name: String,
    /// As [`Scenario::seed`] (the planner's seed).
    pub seed: u64,
    /// As [`Scenario::table`].
    pub table: TableSpec,
    /// As [`Scenario::camera`]: on a lab, the guess the calibration starts from.
    pub camera: CameraSpec,
    /// As [`Scenario::pusher`].
    pub pusher: PusherSpec,
    /// The boxes, in file order (box `i` is the `i`-th `[[box]]`).
    #[serde(rename = "box")]
    pub boxes: Vec<LabBox>,
    /// As [`Scenario::goal_tolerance`].
    pub goal_tolerance: GoalTolerance,
    /// As [`Scenario::limits`].
    pub limits: RunLimits,
}

/// A box of a [`LabScenario`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LabBox {
    /// Key `size`: length (body x), breadth (body y), height, metres.
    #[serde(rename = "size")]
    pub size_m: [f64; 3],
    /// Key `start` where the file gives one: a rough start position, and the body axes the
    /// goal's angle is given in. Without it the body x axis is the length (`size[0]`) side as
    /// the camera sees it, up to the footprint's symmetry.
    #[serde(
        serialize_with = "serialize_opt_pose",
        skip_serializing_if = "Option::is_none"
    )]
    pub start: Option<PlanarPose>,
    /// Key `goal`: `[x, y, theta]`, world frame.
    #[serde(serialize_with = "serialize_pose")]
    pub goal: PlanarPose,
}

impl From<Parsed> for LabScenario {
    fn from(p: Parsed) -> Self {
        Self {
            name: p.name,
            seed: p.seed,
            table: p.table,
            camera: p.camera,
            pusher: p.pusher,
            boxes: p
                .boxes
                .iter()
                .map(|b| LabBox {
                    size_m: b.size_m,
                    start: b.start,
                    goal: b.goal,
                })
                .collect(),
            goal_tolerance: p.goal_tolerance,
            limits: p.limits,
        }
    }
}

fn serialize_opt_pose<S: Serializer>(pose: &Option<PlanarPose>, s: S) -> Result<S::Ok, S::Error> {
    pose.map(|p| [p.x_m, p.y_m, p.theta_rad]).serialize(s)
}

fn serialize_pose<S: Serializer>(pose: &PlanarPose, s: S) -> Result<S::Ok, S::Error> {
    [pose.x_m, pose.y_m, pose.theta_rad].serialize(s)
}

// ---------------------------------------------------------------------------------------------
// Errors
// ---------------------------------------------------------------------------------------------

/// Why a scenario could not be loaded. `origin` is the file path, or the scenario's name when it
/// did not come from a file; `line` is 1-based and `None` only when there is no line to point at
/// (a missing section, a scenario built in code).
#[non_exhaustive]
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("cannot read scenario file {}: {source}", path.display())]
    Read {
        /// The path that was tried.
        path: PathBuf,
        /// What the OS said.
        #[source]
        source: std::io::Error,
    },
    /// No built-in scenario has that name (and no file has that path).
    #[error(
        "`{name}` is neither a scenario file nor a built-in scenario; the built-in scenarios are: {}",
        known.join(", ")
    )]
    UnknownBuiltin {
        /// The name asked for.
        name: String,
        /// The built-in names.
        known: &'static [&'static str],
    },
    /// The text is not valid TOML.
    #[error("{origin}, line {line}: TOML syntax error: {message}")]
    Syntax {
        /// File path or scenario name.
        origin: String,
        /// Where the parser stopped.
        line: usize,
        /// The parser's explanation.
        message: String,
    },
    /// A key the format does not define (the format rejects unknown keys so typos are loud).
    #[error("{origin}{}: unknown key `{field}`; {expected}", at(.line))]
    UnknownKey {
        /// File path or scenario name.
        origin: String,
        /// The key with its section, e.g. `box[1].colour`.
        field: String,
        /// The key's line.
        line: Option<usize>,
        /// The keys allowed there.
        expected: String,
    },
    /// A required section is absent: `[table]`, or every `[[box]]`.
    #[error("{origin}{}: missing required section `{field}`: {what}", at(.line))]
    MissingSection {
        /// File path or scenario name.
        origin: String,
        /// `table` or `box`.
        field: String,
        /// Always `None` for a section that is not there at all.
        line: Option<usize>,
        /// What the section must hold.
        what: &'static str,
    },
    /// A required key is absent from its section.
    #[error("{origin}{}: missing required key `{field}`", at(.line))]
    MissingKey {
        /// The key with its section, e.g. `box[0].mass`.
        field: String,
        /// File path or scenario name.
        origin: String,
        /// The line of the section's header.
        line: Option<usize>,
    },
    /// A value of the wrong type or shape (a string for a number, two numbers for three, a
    /// negative integer where a count is expected).
    #[error("{origin}{}: {}{message}", at(.line), field_prefix(.field.as_deref()))]
    InvalidValue {
        /// File path or scenario name.
        origin: String,
        /// The key, when it could be located.
        field: Option<String>,
        /// The value's line.
        line: Option<usize>,
        /// What the deserializer expected.
        message: String,
    },
    /// NaN or an infinity (TOML has `nan` and `inf` literals).
    #[error("{origin}{}: `{field}` = {value} must be finite (no nan or inf)", at(.line))]
    NonFinite {
        /// File path or scenario name.
        origin: String,
        /// The key.
        field: String,
        /// The value's line.
        line: Option<usize>,
        /// The value as written back.
        value: String,
    },
    /// A size, mass, height, radius, resolution, tolerance or limit that is zero or negative.
    #[error("{origin}{}: `{field}` must be positive, got {value}", at(.line))]
    NotPositive {
        /// File path or scenario name.
        origin: String,
        /// The key.
        field: String,
        /// The value's line.
        line: Option<usize>,
        /// The offending component.
        value: f64,
    },
    /// A noise level or blur that is negative.
    #[error("{origin}{}: `{field}` must not be negative, got {value}", at(.line))]
    Negative {
        /// File path or scenario name.
        origin: String,
        /// The key.
        field: String,
        /// The value's line.
        line: Option<usize>,
        /// The offending value.
        value: f64,
    },
    /// A value outside its allowed interval (friction, field of view, tilt, lighting gradient).
    #[error("{origin}{}: `{field}` = {value} is outside {range}", at(.line))]
    OutOfRange {
        /// File path or scenario name.
        origin: String,
        /// The key.
        field: String,
        /// The value's line.
        line: Option<usize>,
        /// The offending value.
        value: f64,
        /// The allowed interval, e.g. `(0, 2]`.
        range: &'static str,
    },
    /// A box whose footprint fits the table in no orientation.
    #[error(
        "{origin}{}: `{field}`: box {box_id}'s footprint {length_m} x {breadth_m} m fits the {} x {} m table in no orientation",
        at(.line), table_size_m[0], table_size_m[1]
    )]
    BoxLargerThanTable {
        /// File path or scenario name.
        origin: String,
        /// `box[i].size`.
        field: String,
        /// The size's line.
        line: Option<usize>,
        /// The box id.
        box_id: usize,
        /// Footprint length, metres.
        length_m: f64,
        /// Footprint breadth, metres.
        breadth_m: f64,
        /// The table's size, metres.
        table_size_m: [f64; 2],
    },
    /// A box's footprint at its start or goal pose is not entirely on the table.
    #[error(
        "{origin}{}: `{field}`: box {box_id}'s footprint at its {pose_kind} pose leaves the table: corner [{:.4}, {:.4}] is {:.1} mm outside",
        at(.line), corner[0], corner[1], outside_m * 1e3
    )]
    OffTable {
        /// File path or scenario name.
        origin: String,
        /// `box[i].start` or `box[i].goal`.
        field: String,
        /// The pose's line.
        line: Option<usize>,
        /// The box id.
        box_id: usize,
        /// `start` or `goal`.
        pose_kind: &'static str,
        /// The corner farthest off the table, world frame.
        corner: [f64; 2],
        /// How far that corner is outside the table rectangle, metres.
        outside_m: f64,
    },
    /// Two boxes' footprints overlap at their start poses or at their goal poses.
    #[error(
        "{origin}{}: `{field}`: box {box_id} overlaps box {other_id} at their {pose_kind} poses",
        at(.line)
    )]
    Overlap {
        /// File path or scenario name.
        origin: String,
        /// `box[j].start` or `box[j].goal` of the later box.
        field: String,
        /// That pose's line.
        line: Option<usize>,
        /// The later box (whose pose is named by `field`).
        box_id: usize,
        /// The earlier box.
        other_id: usize,
        /// `start` or `goal`.
        pose_kind: &'static str,
    },
    /// A hinge names a box id that does not exist.
    #[error(
        "{origin}{}: `{field}`: hinge {hinge_id} names box {box_id}, but the scenario has only {n_boxes} boxes (ids 0 to {})",
        at(.line), n_boxes.saturating_sub(1)
    )]
    HingeUnknownBox {
        /// File path or scenario name.
        origin: String,
        /// `hinge[k].boxes`.
        field: String,
        /// Its line.
        line: Option<usize>,
        /// The hinge id.
        hinge_id: usize,
        /// The id that does not exist.
        box_id: usize,
        /// How many boxes there are.
        n_boxes: usize,
    },
    /// A hinge joins a box to itself.
    #[error(
        "{origin}{}: `{field}`: hinge {hinge_id} joins box {box_id} to itself; it needs two different boxes",
        at(.line)
    )]
    HingeSameBox {
        /// File path or scenario name.
        origin: String,
        /// `hinge[k].boxes`.
        field: String,
        /// Its line.
        line: Option<usize>,
        /// The hinge id.
        hinge_id: usize,
        /// The box named twice.
        box_id: usize,
    },
    /// A hinge anchor outside both of its boxes' start footprints.
    #[error(
        "{origin}{}: `{field}`: hinge {hinge_id}'s anchor [{}, {}] lies in neither box {}'s nor box {}'s start footprint",
        at(.line), anchor_m[0], anchor_m[1], boxes[0], boxes[1]
    )]
    AnchorOutside {
        /// File path or scenario name.
        origin: String,
        /// `hinge[k].anchor`.
        field: String,
        /// Its line.
        line: Option<usize>,
        /// The hinge id.
        hinge_id: usize,
        /// The anchor, world frame, metres.
        anchor_m: [f64; 2],
        /// The hinge's boxes.
        boxes: [usize; 2],
    },
    /// Goal poses that would tear a hinge apart: the anchor, fixed in both boxes' axes by the
    /// start poses, lands at two different points at the goal poses.
    #[error(
        "{origin}{}: `{field}` breaks hinge {hinge_id}: at the goal poses the anchor lands {:.1} mm apart in box {} and box {} (at most {:.1} mm allowed)",
        at(.line), gap_m * 1e3, boxes[0], boxes[1], HINGE_GOAL_TOLERANCE_M * 1e3
    )]
    HingeBrokenAtGoal {
        /// File path or scenario name.
        origin: String,
        /// `box[j].goal` of the hinge's second box.
        field: String,
        /// That goal's line.
        line: Option<usize>,
        /// The hinge id.
        hinge_id: usize,
        /// The hinge's boxes.
        boxes: [usize; 2],
        /// Distance between the anchor's two images at the goal, metres.
        gap_m: f64,
    },
}

fn at(line: &Option<usize>) -> String {
    line.map_or_else(String::new, |l| format!(", line {l}"))
}

fn field_prefix(field: Option<&str>) -> String {
    field.map_or_else(String::new, |f| format!("`{f}`: "))
}

impl ScenarioError {
    /// The 1-based line of the offending value, when there is one.
    #[must_use]
    pub fn line(&self) -> Option<usize> {
        match self {
            Self::Read { .. } | Self::UnknownBuiltin { .. } => None,
            Self::Syntax { line, .. } => Some(*line),
            Self::UnknownKey { line, .. }
            | Self::MissingSection { line, .. }
            | Self::MissingKey { line, .. }
            | Self::InvalidValue { line, .. }
            | Self::NonFinite { line, .. }
            | Self::NotPositive { line, .. }
            | Self::Negative { line, .. }
            | Self::OutOfRange { line, .. }
            | Self::BoxLargerThanTable { line, .. }
            | Self::OffTable { line, .. }
            | Self::Overlap { line, .. }
            | Self::HingeUnknownBox { line, .. }
            | Self::HingeSameBox { line, .. }
            | Self::AnchorOutside { line, .. }
            | Self::HingeBrokenAtGoal { line, .. } => *line,
        }
    }

    /// The offending field with its section, e.g. `box[1].friction`, `table.size`, `seed`.
    #[must_use]
    pub fn field(&self) -> Option<&str> {
        match self {
            Self::Read { .. } | Self::UnknownBuiltin { .. } | Self::Syntax { .. } => None,
            Self::InvalidValue { field, .. } => field.as_deref(),
            Self::UnknownKey { field, .. }
            | Self::MissingSection { field, .. }
            | Self::MissingKey { field, .. }
            | Self::NonFinite { field, .. }
            | Self::NotPositive { field, .. }
            | Self::Negative { field, .. }
            | Self::OutOfRange { field, .. }
            | Self::BoxLargerThanTable { field, .. }
            | Self::OffTable { field, .. }
            | Self::Overlap { field, .. }
            | Self::HingeUnknownBox { field, .. }
            | Self::HingeSameBox { field, .. }
            | Self::AnchorOutside { field, .. }
            | Self::HingeBrokenAtGoal { field, .. } => Some(field),
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Loading
// ---------------------------------------------------------------------------------------------

impl LabScenario {
    /// Parses and validates a lab file from TOML text, as [`Scenario::from_toml_str`] does a
    /// scenario file.
    ///
    /// # Errors
    /// As [`Scenario::from_toml_str`], but for a box's missing `start`, `mass` or `friction`.
    pub fn from_toml_str(text: &str, default_name: &str) -> Result<Self, ScenarioError> {
        parse_lab(text, default_name, default_name)
    }

    /// Reads, parses and validates a lab file, as [`Scenario::load`] does a scenario file.
    ///
    /// # Errors
    /// As [`Scenario::load`], but for a box's missing `start`, `mass` or `friction`.
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let (text, stem) = read(path)?;
        parse_lab(&text, &stem, &path.display().to_string())
    }

    /// The lab file at `file_or_name` if that path is a file, else the lab view
    /// ([`Scenario::lab`]) of the built-in scenario of that name; as [`Scenario::resolve`].
    ///
    /// # Errors
    /// As [`Scenario::resolve`].
    pub fn resolve(file_or_name: &str) -> Result<Self, ScenarioError> {
        match resolve_path(file_or_name) {
            Some(path) => Self::load(path),
            None => Scenario::builtin(file_or_name).map(|s| s.lab()),
        }
    }

    /// The same table with every box's start forgotten: boxes are then told apart by their
    /// sizes alone.
    #[must_use]
    pub fn without_starts(mut self) -> Self {
        for b in &mut self.boxes {
            b.start = None;
        }
        self
    }

    /// The lab file's text: [`LabScenario::from_toml_str`] reads it back as the same table.
    ///
    /// # Errors
    /// The TOML writer's message (it refuses nothing a validated lab file holds).
    pub fn to_toml(&self) -> Result<String, String> {
        toml::to_string(self).map_err(|e| e.to_string())
    }

    /// The boxes' heights, metres, in file order.
    pub fn heights_m(&self) -> impl Iterator<Item = f64> + '_ {
        self.boxes.iter().map(|b| b.size_m[2])
    }
}

impl Scenario {
    /// What a lab would know of this table: everything but the boxes' masses, frictions and
    /// supports and the hinges; the starts kept.
    #[must_use]
    pub fn lab(&self) -> LabScenario {
        LabScenario::from(Parsed::from(self))
    }
}

impl Scenario {
    /// Parses and validates a scenario from TOML text. `default_name` is the name when the text
    /// has no `name` key, and names the scenario in errors.
    ///
    /// # Errors
    /// A [`ScenarioError`] naming the field and line for any syntax error, unknown key, missing
    /// section or key, wrong type, or failed validation rule.
    pub fn from_toml_str(text: &str, default_name: &str) -> Result<Self, ScenarioError> {
        parse(text, default_name, default_name)
    }

    /// Reads, parses and validates a scenario file. The name defaults to the file stem; errors
    /// name the path.
    ///
    /// # Errors
    /// [`ScenarioError::Read`] when the file cannot be read, otherwise as
    /// [`Scenario::from_toml_str`].
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let (text, stem) = read(path)?;
        parse(&text, &stem, &path.display().to_string())
    }

    /// One of the scenarios shipped in `assets/scenarios/`, embedded in the binary.
    ///
    /// # Errors
    /// [`ScenarioError::UnknownBuiltin`] (listing the built-in names) for an unknown name.
    pub fn builtin(name: &str) -> Result<Self, ScenarioError> {
        let (_, text) = BUILTINS.iter().find(|(n, _)| *n == name).ok_or_else(|| {
            ScenarioError::UnknownBuiltin {
                name: name.to_owned(),
                known: &BUILTIN_NAMES,
            }
        })?;
        parse(text, name, &format!("{name}.toml (built-in)"))
    }

    /// The names [`Scenario::builtin`] accepts.
    #[must_use]
    pub fn builtin_names() -> &'static [&'static str] {
        &BUILTIN_NAMES
    }

    /// The scenario file at `file_or_name` if that path is a file, else the built-in scenario of
    /// that name.
    ///
    /// # Errors
    /// As [`Scenario::load`] for a file; for anything else, [`ScenarioError::UnknownBuiltin`]
    /// unless it looks like a path (has a directory separator or ends in `.toml`), in which case
    /// [`ScenarioError::Read`] for the missing file.
    pub fn resolve(file_or_name: &str) -> Result<Self, ScenarioError> {
        match resolve_path(file_or_name) {
            Some(path) => Self::load(path),
            None => Self::builtin(file_or_name),
        }
    }

    /// Checks every validation rule of the format on a scenario built or modified in code.
    /// Errors carry the field but no line.
    ///
    /// # Errors
    /// The first rule broken, as a [`ScenarioError`].
    pub fn validate(&self) -> Result<(), ScenarioError> {
        validate(
            &Parsed::from(self),
            &Ctx {
                origin: self.name.clone(),
                lines: HashMap::new(),
            },
        )
    }

    /// The corners of box `i`'s footprint at `pose`; see [`BoxSpec::footprint_corners`].
    ///
    /// # Panics
    /// When `i >= self.boxes.len()`.
    #[must_use]
    pub fn box_footprint_corners(&self, i: usize, pose: &PlanarPose) -> [[f64; 2]; 4] {
        self.boxes[i].footprint_corners(pose)
    }
}

/// A file's text and stem (the default name).
fn read(path: &Path) -> Result<(String, String), ScenarioError> {
    let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let stem = path.file_stem().map_or_else(
        || "scenario".to_owned(),
        |s| s.to_string_lossy().into_owned(),
    );
    Ok((text, stem))
}

/// `file_or_name` as a path to load: an existing file, or a name that looks like a path (a
/// directory separator, or `.toml` at the end) and is no built-in's; `None` for a built-in name.
fn resolve_path(file_or_name: &str) -> Option<&Path> {
    let path = Path::new(file_or_name);
    if path.is_file() {
        return Some(path);
    }
    let looks_like_path = file_or_name.contains(std::path::MAIN_SEPARATOR)
        || file_or_name.contains('/')
        || path.extension().is_some_and(|e| e == "toml");
    (looks_like_path && !BUILTIN_NAMES.contains(&file_or_name)).then_some(path)
}

// ---------------------------------------------------------------------------------------------
// The file format as written (private): every value spanned so errors can name its line.
// ---------------------------------------------------------------------------------------------

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawScenario {
    name: Option<Spanned<String>>,
    seed: Option<Spanned<u64>>,
    table: Option<Spanned<RawTable>>,
    camera: Option<RawCamera>,
    pusher: Option<RawPusher>,
    #[serde(rename = "box")]
    boxes: Option<Spanned<Vec<Spanned<RawBox>>>>,
    #[serde(rename = "hinge", default)]
    hinges: Vec<RawHinge>,
    goal_tolerance: Option<RawGoalTolerance>,
    limits: Option<RawLimits>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTable {
    center: Spanned<[f64; 2]>,
    size: Spanned<[f64; 2]>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCamera {
    height: Option<Spanned<f64>>,
    resolution: Option<Spanned<[u32; 2]>>,
    fov_deg: Option<Spanned<f64>>,
    noise_std: Option<Spanned<f64>>,
    tilt_deg: Option<Spanned<f64>>,
    lighting_gradient: Option<Spanned<f64>>,
    blur_px: Option<Spanned<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPusher {
    radius: Option<Spanned<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBox {
    size: Spanned<[f64; 3]>,
    mass: Option<Spanned<f64>>,
    friction: Option<Spanned<f64>>,
    start: Option<Spanned<[f64; 3]>>,
    goal: Spanned<[f64; 3]>,
    support: Option<Spanned<String>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawHinge {
    boxes: Spanned<[usize; 2]>,
    anchor: Spanned<[f64; 2]>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawGoalTolerance {
    position: Option<Spanned<f64>>,
    angle: Option<Spanned<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLimits {
    max_pushes: Option<Spanned<u32>>,
}

/// Where errors point: the scenario's origin and the line of every field read from text.
struct Ctx {
    origin: String,
    lines: HashMap<String, usize>,
}

impl Ctx {
    fn line(&self, field: &str) -> Option<usize> {
        self.lines.get(field).copied()
    }
}

/// Records spanned values' lines in a [`Ctx`] while unwrapping them.
struct Recorder<'a> {
    text: &'a str,
    lines: HashMap<String, usize>,
}

impl Recorder<'_> {
    fn take<T>(&mut self, field: String, v: Spanned<T>) -> T {
        self.lines.insert(field, line_of(self.text, v.span().start));
        v.into_inner()
    }

    fn take_or<T>(&mut self, field: String, v: Option<Spanned<T>>, default: T) -> T {
        v.map_or(default, |v| self.take(field, v))
    }
}

fn pose(v: [f64; 3]) -> PlanarPose {
    PlanarPose::new(v[0], v[1], v[2])
}

/// A scenario or lab file as read and validated: a box's truth and start may be absent.
#[derive(Debug, Clone)]
struct Parsed {
    name: String,
    seed: u64,
    table: TableSpec,
    camera: CameraSpec,
    pusher: PusherSpec,
    boxes: Vec<ParsedBox>,
    hinges: Vec<HingeSpec>,
    goal_tolerance: GoalTolerance,
    limits: RunLimits,
}

/// A `[[box]]` as read: only the size and the goal are required of every file.
#[derive(Debug, Clone, Copy)]
struct ParsedBox {
    size_m: [f64; 3],
    mass_kg: Option<f64>,
    friction: Option<f64>,
    start: Option<PlanarPose>,
    goal: PlanarPose,
    support: SupportKind,
}

impl From<&Scenario> for Parsed {
    fn from(s: &Scenario) -> Self {
        Self {
            name: s.name.clone(),
            seed: s.seed,
            table: s.table,
            camera: s.camera,
            pusher: s.pusher,
            boxes: s
                .boxes
                .iter()
                .map(|b| ParsedBox {
                    size_m: b.size_m,
                    mass_kg: Some(b.mass_kg),
                    friction: Some(b.friction),
                    start: Some(b.start),
                    goal: b.goal,
                    support: b.support,
                })
                .collect(),
            hinges: s.hinges.clone(),
            goal_tolerance: s.goal_tolerance,
            limits: s.limits,
        }
    }
}

/// A scenario file: every box's mass, friction and start required, checked before the rest.
fn parse(text: &str, default_name: &str, origin: &str) -> Result<Scenario, ScenarioError> {
    let (p, ctx) = parse_text(text, default_name, origin)?;
    let mut boxes = Vec::with_capacity(p.boxes.len());
    for (i, b) in p.boxes.iter().enumerate() {
        let missing = |key: &str| ScenarioError::MissingKey {
            origin: origin.to_owned(),
            field: format!("box[{i}].{key}"),
            line: ctx.line(&format!("box[{i}]")),
        };
        boxes.push(BoxSpec {
            size_m: b.size_m,
            mass_kg: b.mass_kg.ok_or_else(|| missing("mass"))?,
            friction: b.friction.ok_or_else(|| missing("friction"))?,
            start: b.start.ok_or_else(|| missing("start"))?,
            goal: b.goal,
            support: b.support,
        });
    }
    validate(&p, &ctx)?;
    Ok(Scenario {
        name: p.name,
        seed: p.seed,
        table: p.table,
        camera: p.camera,
        pusher: p.pusher,
        boxes,
        hinges: p.hinges,
        goal_tolerance: p.goal_tolerance,
        limits: p.limits,
    })
}

/// A lab file: what [`parse`] reads, each box's mass, friction and start optional.
fn parse_lab(text: &str, default_name: &str, origin: &str) -> Result<LabScenario, ScenarioError> {
    let (p, ctx) = parse_text(text, default_name, origin)?;
    validate(&p, &ctx)?;
    Ok(LabScenario::from(p))
}

/// Reads the text (syntax, keys, types); not validated.
fn parse_text(
    text: &str,
    default_name: &str,
    origin: &str,
) -> Result<(Parsed, Ctx), ScenarioError> {
    let de = toml::de::Deserializer::parse(text).map_err(|e| ScenarioError::Syntax {
        origin: origin.to_owned(),
        line: e.span().map_or(1, |s| line_of(text, s.start)),
        message: e.message().trim().to_owned(),
    })?;
    let raw = RawScenario::deserialize(de).map_err(|e| classify(text, origin, &e))?;

    let mut rec = Recorder {
        text,
        lines: HashMap::new(),
    };
    let name = rec.take_or("name".into(), raw.name, default_name.to_owned());
    let seed = rec.take_or("seed".into(), raw.seed, 0);

    let Some(table) = raw.table else {
        return Err(ScenarioError::MissingSection {
            origin: origin.to_owned(),
            field: "table".into(),
            line: None,
            what: "add `[table]` with `center` and `size`",
        });
    };
    let table_line = line_of(text, table.span().start);
    rec.lines.insert("table".into(), table_line);
    let table = table.into_inner();
    let table = TableSpec {
        center: rec.take("table.center".into(), table.center),
        size: rec.take("table.size".into(), table.size),
    };

    let d = CameraSpec::default();
    let camera = match raw.camera {
        None => d,
        Some(c) => CameraSpec {
            height_m: rec.take_or("camera.height".into(), c.height, d.height_m),
            resolution: rec.take_or("camera.resolution".into(), c.resolution, d.resolution),
            fov_deg: rec.take_or("camera.fov_deg".into(), c.fov_deg, d.fov_deg),
            noise_std: rec.take_or("camera.noise_std".into(), c.noise_std, d.noise_std),
            tilt_deg: rec.take_or("camera.tilt_deg".into(), c.tilt_deg, d.tilt_deg),
            lighting_gradient: rec.take_or(
                "camera.lighting_gradient".into(),
                c.lighting_gradient,
                d.lighting_gradient,
            ),
            blur_px: rec.take_or("camera.blur_px".into(), c.blur_px, d.blur_px),
        },
    };

    let d = PusherSpec::default();
    let pusher = PusherSpec {
        radius_m: rec.take_or(
            "pusher.radius".into(),
            raw.pusher.and_then(|p| p.radius),
            d.radius_m,
        ),
    };

    let raw_boxes = match raw.boxes {
        Some(b) if !b.get_ref().is_empty() => b.into_inner(),
        other => {
            return Err(ScenarioError::MissingSection {
                origin: origin.to_owned(),
                field: "box".into(),
                line: other.map(|b| line_of(text, b.span().start)),
                what: "add at least one `[[box]]` with size, mass, friction, start and goal",
            });
        }
    };
    let mut boxes = Vec::with_capacity(raw_boxes.len());
    for (i, b) in raw_boxes.into_iter().enumerate() {
        rec.lines
            .insert(format!("box[{i}]"), line_of(text, b.span().start));
        let b = b.into_inner();
        let support_field = format!("box[{i}].support");
        let support = match b.support {
            None => SupportKind::Uniform,
            Some(v) => {
                let line = line_of(text, v.span().start);
                SupportKind::parse(v.get_ref()).map_err(|message| ScenarioError::InvalidValue {
                    origin: origin.to_owned(),
                    field: Some(support_field.clone()),
                    line: Some(line),
                    message,
                })?
            }
        };
        boxes.push(ParsedBox {
            size_m: rec.take(format!("box[{i}].size"), b.size),
            mass_kg: b.mass.map(|v| rec.take(format!("box[{i}].mass"), v)),
            friction: b
                .friction
                .map(|v| rec.take(format!("box[{i}].friction"), v)),
            start: b
                .start
                .map(|v| pose(rec.take(format!("box[{i}].start"), v))),
            goal: pose(rec.take(format!("box[{i}].goal"), b.goal)),
            support,
        });
    }

    let hinges = raw
        .hinges
        .into_iter()
        .enumerate()
        .map(|(k, h)| HingeSpec {
            boxes: rec.take(format!("hinge[{k}].boxes"), h.boxes),
            anchor_m: rec.take(format!("hinge[{k}].anchor"), h.anchor),
        })
        .collect();

    let d = GoalTolerance::default();
    let (position, angle) = raw
        .goal_tolerance
        .map_or((None, None), |g| (g.position, g.angle));
    let goal_tolerance = GoalTolerance {
        position_m: rec.take_or("goal_tolerance.position".into(), position, d.position_m),
        angle_rad: rec.take_or("goal_tolerance.angle".into(), angle, d.angle_rad),
    };

    let d = RunLimits::default();
    let limits = RunLimits {
        max_pushes: rec.take_or(
            "limits.max_pushes".into(),
            raw.limits.and_then(|l| l.max_pushes),
            d.max_pushes,
        ),
    };

    let parsed = Parsed {
        name,
        seed,
        table,
        camera,
        pusher,
        boxes,
        hinges,
        goal_tolerance,
        limits,
    };
    let ctx = Ctx {
        origin: origin.to_owned(),
        lines: rec.lines,
    };
    Ok((parsed, ctx))
}

/// Turns a deserialization error (the text is valid TOML) into the matching variant.
fn classify(text: &str, origin: &str, e: &toml::de::Error) -> ScenarioError {
    let message = e.message().trim();
    let span = e.span();
    let line = span.clone().map(|s| line_of(text, s.start));
    let found = span.map(|s| locate(text, &s)).unwrap_or_default();
    let section = found.section;
    let join = |key: &str| {
        if section.is_empty() {
            key.to_owned()
        } else {
            format!("{section}.{key}")
        }
    };
    if let Some(rest) = message.strip_prefix("unknown field ") {
        let key = backticked(rest).unwrap_or(rest);
        // An unknown section is reported on its own header line: name the header itself.
        let field = match found.header {
            Some(header) if header.rsplit('.').next() == Some(key) => header,
            _ => join(key),
        };
        let expected = rest
            .split_once(", ")
            .map_or("no keys are allowed here", |(_, e)| e)
            .to_owned();
        return ScenarioError::UnknownKey {
            origin: origin.to_owned(),
            field,
            line,
            expected,
        };
    }
    if let Some(rest) = message.strip_prefix("missing field ") {
        let key = backticked(rest).unwrap_or(rest);
        return ScenarioError::MissingKey {
            origin: origin.to_owned(),
            field: join(key),
            line,
        };
    }
    ScenarioError::InvalidValue {
        origin: origin.to_owned(),
        field: found.key.map(|k| join(&k)),
        line,
        message: message.to_owned(),
    }
}

/// The first `` `quoted` `` word of `s`.
fn backticked(s: &str) -> Option<&str> {
    let start = s.find('`')? + 1;
    let len = s[start..].find('`')?;
    Some(&s[start..start + len])
}

/// Where a span sits, for messages.
#[derive(Default)]
struct Located {
    /// The section in force at the span: `box[1]`, `camera`, or empty at top level.
    section: String,
    /// The bare key assigned on the span's line, if any.
    key: Option<String>,
    /// The header on the span's line, without array index (`lights`, `camera.extra`), if any.
    header: Option<String>,
}

/// Best-effort location of a span by scanning the header lines before it.
fn locate(text: &str, span: &Range<usize>) -> Located {
    let target = line_of(text, span.start);
    let mut found = Located::default();
    let mut counts: HashMap<String, usize> = HashMap::new();
    for (n, raw_line) in text.lines().enumerate().take(target) {
        let l = raw_line.trim();
        let on_target = n + 1 == target;
        if let Some(rest) = l.strip_prefix("[[") {
            if let Some(name) = rest.split("]]").next() {
                let name = name.trim().to_owned();
                let c = counts.entry(name.clone()).or_insert(0);
                found.section = format!("{name}[{c}]");
                *c += 1;
                if on_target {
                    found.header = Some(name);
                }
            }
        } else if let Some(rest) = l.strip_prefix('[') {
            if let Some(name) = rest.split(']').next() {
                found.section = name.trim().to_owned();
                if on_target {
                    found.header = Some(found.section.clone());
                }
            }
        } else if on_target {
            found.key = l
                .split_once('=')
                .map(|(k, _)| k.trim().trim_matches('"').to_owned())
                .filter(|k| !k.is_empty());
        }
    }
    found
}

// ---------------------------------------------------------------------------------------------
// Validation
// ---------------------------------------------------------------------------------------------

fn validate(s: &Parsed, ctx: &Ctx) -> Result<(), ScenarioError> {
    validate_table_camera_pusher(s, ctx)?;
    let bounds = s.table.bounds();
    for (i, b) in s.boxes.iter().enumerate() {
        validate_box(ctx, &s.table, bounds, i, b)?;
    }
    validate_no_overlap(s, ctx)?;
    for (k, h) in s.hinges.iter().enumerate() {
        validate_hinge(s, ctx, k, h)?;
    }
    validate_goal_tolerance_and_limits(s, ctx)
}

/// The table, the camera and the pusher.
fn validate_table_camera_pusher(s: &Parsed, ctx: &Ctx) -> Result<(), ScenarioError> {
    let origin = || ctx.origin.clone();

    let t = &s.table;
    finite(ctx, "table.center", &t.center)?;
    positive(ctx, "table.size", &t.size)?;

    let c = &s.camera;
    positive(ctx, "camera.height", &[c.height_m])?;
    for &r in &c.resolution {
        if r == 0 {
            return Err(ScenarioError::NotPositive {
                origin: origin(),
                field: "camera.resolution".into(),
                line: ctx.line("camera.resolution"),
                value: 0.0,
            });
        }
    }
    positive(ctx, "camera.fov_deg", &[c.fov_deg])?;
    if c.fov_deg >= 180.0 {
        return Err(out_of_range(ctx, "camera.fov_deg", c.fov_deg, "(0, 180)"));
    }
    non_negative(ctx, "camera.noise_std", c.noise_std)?;
    finite(ctx, "camera.tilt_deg", &[c.tilt_deg])?;
    if c.tilt_deg.abs() >= 90.0 {
        return Err(out_of_range(
            ctx,
            "camera.tilt_deg",
            c.tilt_deg,
            "(-90, 90)",
        ));
    }
    finite(ctx, "camera.lighting_gradient", &[c.lighting_gradient])?;
    if !(0.0..=1.0).contains(&c.lighting_gradient) {
        return Err(out_of_range(
            ctx,
            "camera.lighting_gradient",
            c.lighting_gradient,
            "[0, 1]",
        ));
    }
    non_negative(ctx, "camera.blur_px", c.blur_px)?;

    positive(ctx, "pusher.radius", &[s.pusher.radius_m])?;
    Ok(())
}

/// Box `i` on a table whose rectangle is `bounds` (x min, y min, x max, y max): its size, its
/// mass, friction and start where given, its goal, and that it fits on the table at its start and
/// goal.
fn validate_box(
    ctx: &Ctx,
    t: &TableSpec,
    bounds: [f64; 4],
    i: usize,
    b: &ParsedBox,
) -> Result<(), ScenarioError> {
    let origin = || ctx.origin.clone();
    let size_field = format!("box[{i}].size");
    positive(ctx, &size_field, &b.size_m)?;
    if let Some(m) = b.mass_kg {
        positive(ctx, &format!("box[{i}].mass"), &[m])?;
    }
    if let Some(f) = b.friction {
        let f_field = format!("box[{i}].friction");
        finite(ctx, &f_field, &[f])?;
        if !(f > 0.0 && f <= 2.0) {
            return Err(out_of_range(ctx, &f_field, f, "(0, 2]"));
        }
    }
    let poses = [("start", b.start), ("goal", Some(b.goal))];
    for (kind, p) in poses {
        if let Some(p) = p {
            finite(
                ctx,
                &format!("box[{i}].{kind}"),
                &[p.x_m, p.y_m, p.theta_rad],
            )?;
        }
    }
    if !rect_fits(b.size_m[0], b.size_m[1], t.size[0], t.size[1]) {
        return Err(ScenarioError::BoxLargerThanTable {
            origin: origin(),
            line: ctx.line(&size_field),
            field: size_field,
            box_id: i,
            length_m: b.size_m[0],
            breadth_m: b.size_m[1],
            table_size_m: t.size,
        });
    }
    for (kind, p) in poses {
        let Some(p) = p else { continue };
        // Distance of each corner outside the table rectangle (0 inside).
        let (corner, outside_m) = corners(b.size_m, &p)
            .into_iter()
            .map(|q| {
                let dx = (bounds[0] - q[0]).max(q[0] - bounds[2]).max(0.0);
                let dy = (bounds[1] - q[1]).max(q[1] - bounds[3]).max(0.0);
                (q, dx.hypot(dy))
            })
            .fold(
                ([0.0; 2], 0.0),
                |best, c| if c.1 > best.1 { c } else { best },
            );
        if outside_m > GEOMETRY_EPS_M {
            let field = format!("box[{i}].{kind}");
            return Err(ScenarioError::OffTable {
                origin: origin(),
                line: ctx.line(&field),
                field,
                box_id: i,
                pose_kind: kind,
                corner,
                outside_m,
            });
        }
    }
    Ok(())
}

/// No two boxes overlap, at their starts or at their goals.
fn validate_no_overlap(s: &Parsed, ctx: &Ctx) -> Result<(), ScenarioError> {
    let origin = || ctx.origin.clone();
    for kind in ["start", "goal"] {
        let pose_of = |b: &ParsedBox| {
            if kind == "start" {
                b.start
            } else {
                Some(b.goal)
            }
        };
        for (j, bj) in s.boxes.iter().enumerate() {
            let Some(pj) = pose_of(bj) else { continue };
            let cj = corners(bj.size_m, &pj);
            for (i, bi) in s.boxes.iter().enumerate().take(j) {
                let Some(pi) = pose_of(bi) else { continue };
                if footprints_overlap(&corners(bi.size_m, &pi), &cj) {
                    let field = format!("box[{j}].{kind}");
                    return Err(ScenarioError::Overlap {
                        origin: origin(),
                        line: ctx.line(&field),
                        field,
                        box_id: j,
                        other_id: i,
                        pose_kind: kind,
                    });
                }
            }
        }
    }
    Ok(())
}

/// Hinge `k`: two distinct existing boxes, an anchor inside one of them at the start, and goals
/// that keep the anchor together.
fn validate_hinge(s: &Parsed, ctx: &Ctx, k: usize, h: &HingeSpec) -> Result<(), ScenarioError> {
    let origin = || ctx.origin.clone();
    let field = format!("hinge[{k}].boxes");
    let n = s.boxes.len();
    if let Some(&bad) = h.boxes.iter().find(|&&id| id >= n) {
        return Err(ScenarioError::HingeUnknownBox {
            origin: origin(),
            line: ctx.line(&field),
            field,
            hinge_id: k,
            box_id: bad,
            n_boxes: n,
        });
    }
    let [a, b] = h.boxes;
    if a == b {
        return Err(ScenarioError::HingeSameBox {
            origin: origin(),
            line: ctx.line(&field),
            field,
            hinge_id: k,
            box_id: a,
        });
    }
    let anchor_field = format!("hinge[{k}].anchor");
    finite(ctx, &anchor_field, &h.anchor_m)?;
    let (ba, bb) = (&s.boxes[a], &s.boxes[b]);
    let (Some(start_a), Some(start_b)) = (ba.start, bb.start) else {
        let missing = if ba.start.is_none() { a } else { b };
        return Err(ScenarioError::InvalidValue {
            origin: origin(),
            line: ctx.line(&anchor_field),
            field: Some(anchor_field),
            message: format!(
                "box {missing} has no `start`, and a hinge's anchor is given at the start poses"
            ),
        });
    };
    if !contains(ba.size_m, &start_a, h.anchor_m) && !contains(bb.size_m, &start_b, h.anchor_m) {
        return Err(ScenarioError::AnchorOutside {
            origin: origin(),
            line: ctx.line(&anchor_field),
            field: anchor_field,
            hinge_id: k,
            anchor_m: h.anchor_m,
            boxes: h.boxes,
        });
    }
    let at_goal_a = ba
        .goal
        .transform_point(start_a.inverse_transform_point(h.anchor_m));
    let at_goal_b = bb
        .goal
        .transform_point(start_b.inverse_transform_point(h.anchor_m));
    let gap_m = (at_goal_a[0] - at_goal_b[0]).hypot(at_goal_a[1] - at_goal_b[1]);
    if gap_m > HINGE_GOAL_TOLERANCE_M {
        let field = format!("box[{b}].goal");
        return Err(ScenarioError::HingeBrokenAtGoal {
            origin: origin(),
            line: ctx.line(&field),
            field,
            hinge_id: k,
            boxes: h.boxes,
            gap_m,
        });
    }
    Ok(())
}

/// The goal tolerance and the run's limits.
fn validate_goal_tolerance_and_limits(s: &Parsed, ctx: &Ctx) -> Result<(), ScenarioError> {
    let origin = || ctx.origin.clone();
    positive(
        ctx,
        "goal_tolerance.position",
        &[s.goal_tolerance.position_m],
    )?;
    positive(ctx, "goal_tolerance.angle", &[s.goal_tolerance.angle_rad])?;
    if s.limits.max_pushes == 0 {
        return Err(ScenarioError::NotPositive {
            origin: origin(),
            field: "limits.max_pushes".into(),
            line: ctx.line("limits.max_pushes"),
            value: 0.0,
        });
    }
    Ok(())
}

fn finite(ctx: &Ctx, field: &str, values: &[f64]) -> Result<(), ScenarioError> {
    if values.iter().all(|v| v.is_finite()) {
        return Ok(());
    }
    let value = if let [v] = values {
        format!("{v}")
    } else {
        format!("{values:?}")
    };
    Err(ScenarioError::NonFinite {
        origin: ctx.origin.clone(),
        field: field.to_owned(),
        line: ctx.line(field),
        value,
    })
}

fn positive(ctx: &Ctx, field: &str, values: &[f64]) -> Result<(), ScenarioError> {
    finite(ctx, field, values)?;
    match values.iter().find(|&&v| v <= 0.0) {
        None => Ok(()),
        Some(&value) => Err(ScenarioError::NotPositive {
            origin: ctx.origin.clone(),
            field: field.to_owned(),
            line: ctx.line(field),
            value,
        }),
    }
}

fn non_negative(ctx: &Ctx, field: &str, value: f64) -> Result<(), ScenarioError> {
    finite(ctx, field, &[value])?;
    if value < 0.0 {
        return Err(ScenarioError::Negative {
            origin: ctx.origin.clone(),
            field: field.to_owned(),
            line: ctx.line(field),
            value,
        });
    }
    Ok(())
}

fn out_of_range(ctx: &Ctx, field: &str, value: f64, range: &'static str) -> ScenarioError {
    ScenarioError::OutOfRange {
        origin: ctx.origin.clone(),
        field: field.to_owned(),
        line: ctx.line(field),
        value,
        range,
    }
}

// ---------------------------------------------------------------------------------------------
// Geometry
// ---------------------------------------------------------------------------------------------

/// True when a `p x q` rectangle fits inside an `a x b` rectangle in some orientation (all
/// positive). Axis-aligned fit of the sorted sides is not enough: a long thin box can fit
/// diagonally. Carver's condition (1956), as stated by Wetzel, "Rectangles in rectangles",
/// Math. Mag. 73 (2000): with `p >= q`, `a >= b`, it fits iff `p <= a` and `q <= b`, or
/// `p > a`, `q <= b` and `((a + b) / (p + q))^2 + ((a - b) / (p - q))^2 >= 2`.
fn rect_fits(p: f64, q: f64, a: f64, b: f64) -> bool {
    let (p, q) = if p >= q { (p, q) } else { (q, p) };
    let (a, b) = if a >= b { (a, b) } else { (b, a) };
    if p <= a + GEOMETRY_EPS_M && q <= b + GEOMETRY_EPS_M {
        return true;
    }
    if q > b + GEOMETRY_EPS_M {
        return false;
    }
    // Here p > a >= b >= q, so p > q and the division is safe.
    ((a + b) / (p + q)).powi(2) + ((a - b) / (p - q)).powi(2) >= 2.0
}

/// Separating-axis test for two convex quadrilaterals given counter-clockwise (rectangles here).
/// Touching (overlap depth up to 1e-9 m) does not count as overlapping.
fn footprints_overlap(a: &[[f64; 2]; 4], b: &[[f64; 2]; 4]) -> bool {
    for poly in [a, b] {
        for k in 0..2 {
            let e = [poly[k + 1][0] - poly[k][0], poly[k + 1][1] - poly[k][1]];
            let len = e[0].hypot(e[1]);
            if len <= 0.0 {
                continue;
            }
            let axis = [-e[1] / len, e[0] / len];
            let (amin, amax) = project(a, axis);
            let (bmin, bmax) = project(b, axis);
            if amax <= bmin + GEOMETRY_EPS_M || bmax <= amin + GEOMETRY_EPS_M {
                return false;
            }
        }
    }
    true
}

fn project(poly: &[[f64; 2]; 4], axis: [f64; 2]) -> (f64, f64) {
    poly.iter()
        .map(|p| p[0] * axis[0] + p[1] * axis[1])
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), d| {
            (lo.min(d), hi.max(d))
        })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Brute force: some heading in [0, pi/2] gives extents within `a x b`.
    fn fits_by_scan(p: f64, q: f64, a: f64, b: f64) -> bool {
        const STEPS: usize = 20_000;
        (0..=STEPS).any(|k| {
            let t = std::f64::consts::FRAC_PI_2 * k as f64 / STEPS as f64;
            let (s, c) = t.sin_cos();
            p * c + q * s <= a && p * s + q * c <= b
        })
    }

    #[test]
    fn long_thin_box_fits_diagonally() {
        // 1.2 m exceeds both sides of the 1 m square, yet fits along the diagonal.
        assert!(rect_fits(1.2, 0.05, 1.0, 1.0));
        assert!(!rect_fits(1.5, 0.05, 1.0, 1.0));
        assert!(rect_fits(0.7, 0.5, 0.5, 0.7));
        assert!(!rect_fits(0.71, 0.5, 0.5, 0.7));
    }

    #[test]
    fn touching_rectangles_do_not_overlap() {
        let b = BoxSpec {
            size_m: [0.1, 0.1, 0.1],
            mass_kg: 1.0,
            friction: 0.5,
            start: PlanarPose::default(),
            goal: PlanarPose::default(),
            support: SupportKind::Uniform,
        };
        let a = b.footprint_corners(&PlanarPose::new(0.0, 0.0, 0.0));
        let touching = b.footprint_corners(&PlanarPose::new(0.1, 0.0, 0.0));
        let into = b.footprint_corners(&PlanarPose::new(0.0999, 0.0, 0.0));
        assert!(!footprints_overlap(&a, &touching));
        assert!(footprints_overlap(&a, &into));
        // A diamond whose tip pokes 1 mm into the square's right edge, and one 1 mm clear.
        let d = 0.05 * std::f64::consts::SQRT_2;
        let tip_in = b.footprint_corners(&PlanarPose::new(
            0.05 + d - 0.001,
            0.0,
            std::f64::consts::FRAC_PI_4,
        ));
        let tip_out = b.footprint_corners(&PlanarPose::new(
            0.05 + d + 0.001,
            0.0,
            std::f64::consts::FRAC_PI_4,
        ));
        assert!(footprints_overlap(&a, &tip_in));
        assert!(!footprints_overlap(&a, &tip_out));
    }

    proptest! {
        #[test]
        fn carver_agrees_with_a_scan(p in 0.01f64..1.5, q in 0.01f64..1.0, a in 0.05f64..1.0, b in 0.05f64..1.0) {
            // Slack of 1e-3 either way covers the scan's angular resolution.
            if fits_by_scan(p, q, a - 1e-3, b - 1e-3) {
                prop_assert!(rect_fits(p, q, a, b));
            }
            if rect_fits(p, q, a, b) {
                prop_assert!(fits_by_scan(p, q, a + 1e-3, b + 1e-3));
            }
        }

        #[test]
        fn overlap_is_symmetric(x in -0.2f64..0.2, y in -0.2f64..0.2, t in -3.2f64..3.2) {
            let b = BoxSpec {
                size_m: [0.1, 0.06, 0.05],
                mass_kg: 1.0,
                friction: 0.5,
                start: PlanarPose::default(),
                goal: PlanarPose::default(),
                support: SupportKind::Uniform,
            };
            let c0 = b.footprint_corners(&PlanarPose::new(0.0, 0.0, 0.3));
            let c1 = b.footprint_corners(&PlanarPose::new(x, y, t));
            prop_assert_eq!(footprints_overlap(&c0, &c1), footprints_overlap(&c1, &c0));
            // A box's centre inside the other footprint implies overlap.
            if b.footprint_contains(&PlanarPose::new(0.0, 0.0, 0.3), [x, y]) {
                prop_assert!(footprints_overlap(&c0, &c1));
            }
        }
    }
}
