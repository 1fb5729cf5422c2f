//! `slp gen`: random push problems as scenario files (`docs/scenario-format.md`).
//!
//! Each scenario puts 1 to 8 boxes (sizes 4-12 cm by 4-12 cm, 4-6 cm high, 0.2-0.6 kg, friction
//! 0.2-0.8) on the three-boxes table (centre `[0.45, 0.0]`, size `[0.50, 0.70]`) at random
//! start and goal poses such that
//! - footprints keep [`CLEARANCE_M`] from each other at the starts, at the goals, and between a
//!   goal and another box's start (room for the pusher between them), and stay on the table;
//! - every pose is pushable: the circle the pusher sweeps around the box (half the box plus
//!   pusher radius plus approach gap) lies inside the arm's [`reach_ring`] with
//!   [`REACH_MARGIN_M`] to spare, and the scripted centre-of-edge push of `slp track` (from 3 cm
//!   before contact to 5 cm past it) is [`IkReach`]-reachable from all four edges;
//! - each goal is at least [`MIN_TRAVEL_M`] from its start.
//!
//! With `--hinges N` (1 or 2), boxes 0..=N form a hinged chain: box `k` and box `k + 1` are
//! joined by a vertical hinge whose anchor lies [`HINGE_INSET_M`] inside box `k`'s +x face, with
//! box `k + 1`'s -x face [`HINGE_GAP_M`] beyond that face (the geometry of the built-in
//! `hinged-chain`, with random sizes and a random sideways offset of the anchor). The chain is
//! placed as one articulated object (box 0's pose and the bends `theta_{k+1} - theta_k`), at its
//! start and at its goal, so the goal respects every hinge by construction (the anchor is the
//! same point in both boxes' goal poses up to the file's 0.1 mm rounding) and each bend stays
//! within [`BEND_RANGE_USE`] of the hinge's free range (where the two footprints do not touch,
//! [`slp_planner::HingedPair::bend_range`]). Chain members keep [`CHAIN_MARGIN_M`] from each
//! other instead of [`CLEARANCE_M`]; everything else (table, reach, travel, the clearance to
//! the other boxes and between one member's goal and another's start) is as for free boxes.
//!
//! With `--supports LIST` (kinds of the scenario key `support`: `uniform`, `corners`, `ring`,
//! `random`), every box gets a `support` drawn uniformly from the list (`random` with a drawn
//! seed: `random:SEED`), from a stream of its own, so the boxes, poses and everything else are
//! those of the same seed without the flag. Without it no box has the key (the uniform grid)
//! and the files are as before the flag existed.
//!
//! With `--wide`, every draw widens to a held-out distribution ([`WIDE_SIZE_M`],
//! [`WIDE_HEIGHT_M`], [`WIDE_FRICTION`], [`WIDE_MASS_KG`], [`WIDE_PUSHER_RADIUS_MM`] and a
//! camera whose height, field of view, resolution and pixel noise vary about the defaults while
//! it keeps [`VIEW_HALF_M`] about the table's centre in view; chain members keep their
//! footprints, fixed by the hinge geometry, and widen the rest). Reach and pushability are
//! checked with the scenario's own pusher, and footprints keep the larger of [`CLEARANCE_M`]
//! and the pusher's diameter apart. With `--touching P`, a fraction `P` of the scenarios of two
//! boxes or more start box 1 touching box 0 face to face, 0 to [`TOUCH_GAP_M`] apart. Both
//! draw on streams of their own: a seed's box counts are the same with them as without, and
//! without them the files are byte for byte those before the flags existed; the poses, drawn
//! around the new boxes, differ.
//!
//! Determinism: scenario `k` of seed `S` comes from its own random stream seeded by `(S, k)`,
//! so the same seed gives the same files, and `--count 10` gives the first ten files of
//! `--count 50`. Every file is validated with the scenario parser before it is written.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use slp_control::RobotModel;
use slp_hal::PlanarPose;
use slp_hal::math::SplitMix64 as Rng;
use slp_planner::{Annulus, BendRange, BoxSize, HingedPair, Reach, Viscous};
use slp_sim::scenario::{Scenario, SupportKind};

use crate::cli::{EXIT_BAD_INPUT, EXIT_FAULT};
use crate::runtime::reach::{IkReach, RING_HEADINGS_RAD, reach_ring};

/// Most boxes per scenario.
pub const MAX_BOXES: usize = 8;
/// Least distance between two footprints (where both are at the same time, or a goal and a
/// start), m: a pusher of radius 0.015 fits between them.
pub const CLEARANCE_M: f64 = 0.03;
/// Least distance between a footprint and the table edge, m.
pub const TABLE_MARGIN_M: f64 = 0.01;
/// Least distance between a box's start and goal centres, m.
pub const MIN_TRAVEL_M: f64 = 0.05;
/// Slack inside the measured reach ring, m.
pub const REACH_MARGIN_M: f64 = 0.02;
/// The table of the three-boxes scenario: centre and size, m.
pub const TABLE_CENTER_M: [f64; 2] = [0.45, 0.0];
/// See [`TABLE_CENTER_M`].
pub const TABLE_SIZE_M: [f64; 2] = [0.50, 0.70];
/// Pusher radius, m.
pub const PUSHER_RADIUS_M: f64 = 0.015;

/// Most hinges per scenario (a chain of three boxes).
pub const MAX_HINGES: usize = 2;
/// How far inside box `k`'s +x face a generated hinge's anchor lies, m.
pub const HINGE_INSET_M: f64 = 0.002;
/// The gap between box `k`'s +x face and box `k + 1`'s -x face at a straight hinge, m. With
/// 5 mm (the built-in `hinged-pair`'s) the camera merged bent neighbours or misjudged a box's
/// size by 4-6 mm in 2 of 6 generated scenarios; with 15 mm (the built-in `hinged-chain`'s) and
/// [`CHAIN_MARGIN_M`] none did.
pub const HINGE_GAP_M: f64 = 0.015;
/// The fraction of a hinge's free bend range that generated bends use.
pub const BEND_RANGE_USE: f64 = 0.6;
/// Least distance between two members of a hinged chain, m (the bend range's margin): enough
/// for the camera to see two boxes.
pub const CHAIN_MARGIN_M: f64 = 0.008;

/// `--wide`: the range of a box's length and breadth, m (chain members keep their own).
pub const WIDE_SIZE_M: [f64; 2] = [0.05, 0.13];
/// `--wide`: the range of a box's height, m.
pub const WIDE_HEIGHT_M: [f64; 2] = [0.03, 0.08];
/// `--wide`: the range of a box's friction.
pub const WIDE_FRICTION: [f64; 2] = [0.15, 0.9];
/// `--wide`: the range of a box's mass, kg.
pub const WIDE_MASS_KG: [f64; 2] = [0.15, 0.8];
/// `--wide`: the pusher's radius, whole millimetres in this range.
pub const WIDE_PUSHER_RADIUS_MM: [u32; 2] = [12, 20];
/// `--wide`: the camera's height above the table, m (the lower end raised where the field of
/// view needs it, [`VIEW_HALF_M`]).
pub const WIDE_CAMERA_HEIGHT_M: [f64; 2] = [1.0, 1.4];
/// `--wide`: the camera's horizontal field of view, degrees.
pub const WIDE_FOV_DEG: [f64; 2] = [50.0, 70.0];
/// `--wide`: the camera's resolutions (all 4:3, as the default's).
pub const WIDE_RESOLUTIONS: [[u32; 2]; 3] = [[640, 480], [800, 600], [960, 720]];
/// `--wide`: the range of the camera's pixel noise, grey levels.
pub const WIDE_NOISE_STD: [f64; 2] = [0.0, 4.0];
/// Half the side of the square about the table's centre that a `--wide` camera sees on the
/// table's plane in both image directions, m: the table's larger half extent (0.35) and 5 cm.
pub const VIEW_HALF_M: f64 = 0.40;
/// `--touching`: the largest gap between box 1's start and box 0's, m.
pub const TOUCH_GAP_M: f64 = 0.001;

/// How far before the contact `slp track`'s push comes down, m.
const APPROACH_GAP_M: f64 = 0.03;
/// How far past the contact it pushes, m.
const PUSH_PAST_CONTACT_M: f64 = 0.05;
/// Pose samples per box placement before the attempt starts over.
const PLACEMENT_TRIES: usize = 400;
/// Whole-scenario attempts before giving up.
const SCENARIO_ATTEMPTS: usize = 60;

/// An inclusive range of box counts, `min <= max`, both in `1..=MAX_BOXES`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BoxRange {
    /// Fewest boxes.
    pub min: usize,
    /// Most boxes.
    pub max: usize,
}

impl std::fmt::Display for BoxRange {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.min == self.max {
            write!(f, "{}", self.min)
        } else {
            write!(f, "{}..{}", self.min, self.max)
        }
    }
}

/// Parses `--boxes`: `N` or `A..B` (also `A..=B`), inclusive at both ends, with
/// `1 <= A <= B <= 8`.
///
/// # Errors
/// A message saying what was expected and what was given.
pub fn parse_box_range(s: &str) -> Result<BoxRange, String> {
    let t = s.trim();
    let bad = |why: &str| {
        format!(
            "expected a box count N or a range A..B (inclusive) within 1..{MAX_BOXES}, got `{s}`: {why}"
        )
    };
    let num = |p: &str| {
        p.trim()
            .parse::<usize>()
            .map_err(|_| bad(&format!("`{}` is not a whole number", p.trim())))
    };
    let (min, max) = match t.split_once("..") {
        Some((a, b)) => (num(a)?, num(b.strip_prefix('=').unwrap_or(b))?),
        None => {
            let n = num(t)?;
            (n, n)
        }
    };
    if min == 0 {
        return Err(bad("at least one box"));
    }
    if max > MAX_BOXES {
        return Err(bad(&format!("at most {MAX_BOXES} boxes")));
    }
    if min > max {
        return Err(bad("the range is empty"));
    }
    Ok(BoxRange { min, max })
}

/// Flags of `slp gen`.
#[derive(clap::Args, Debug, Clone)]
pub struct GenArgs {
    /// How many scenario files to write.
    #[arg(long, default_value_t = 50, value_parser = clap::value_parser!(u64).range(1..=100_000))]
    pub count: u64,
    /// Boxes per scenario: `N`, or `A..B` inclusive (each file draws its count uniformly), within
    /// 1..8.
    #[arg(long, default_value = "1..4", value_parser = parse_box_range)]
    pub boxes: BoxRange,
    /// Seed of the generator: the same seed writes the same files.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Hinges per scenario, 0 to 2: boxes 0..=N form a hinged chain (so every scenario needs at
    /// least N + 1 boxes: e.g. `--hinges 1 --boxes 2..3`).
    #[arg(long, default_value_t = 0)]
    pub hinges: usize,
    /// Directory for the files `gen-<seed>-<k>.toml` (created if missing).
    #[arg(long, default_value = "scenarios/generated")]
    pub out: PathBuf,
    /// Support layouts to draw each box's `support` from, comma-separated (e.g.
    /// `uniform,corners,ring,random`), uniformly and seeded; `random` gets a drawn seed. The
    /// boxes and poses are those of the same `--seed` without it. Default: no `support` key
    /// (every box on the uniform grid).
    #[arg(long, value_delimiter = ',', value_enum)]
    pub supports: Vec<SupportDraw>,
    /// Widen every draw to the held-out distribution: sizes 5-13 cm, heights 3-8 cm, friction
    /// 0.15-0.9, masses 0.15-0.8 kg, pusher radius 12-20 mm, the camera's height, field of
    /// view, resolution and pixel noise varied about the defaults with the table in view. The
    /// box count is the same `--seed`'s; the rest is drawn afresh.
    #[arg(long)]
    pub wide: bool,
    /// The fraction (0 to 1) of scenarios whose box 1 starts touching box 0 face to face, 0 to
    /// 1 mm apart (a scenario of one box has nothing to touch). Not with `--hinges`.
    #[arg(long, default_value_t = 0.0, value_parser = parse_fraction)]
    pub touching: f64,
}

/// Parses `--touching`: a number from 0 to 1.
///
/// # Errors
/// A message saying what was expected and what was given.
pub fn parse_fraction(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if (0.0..=1.0).contains(&v) => Ok(v),
        _ => Err(format!("expected a fraction from 0 to 1, got `{s}`")),
    }
}

/// The draws beyond the ordinary ones: `--wide` and `--touching`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Widen {
    /// `--wide`: every draw from the held-out ranges (the `WIDE_*` constants).
    pub wide: bool,
    /// `--touching`: the fraction of scenarios (of two boxes or more) whose box 1 starts
    /// touching box 0, in `[0, 1]`.
    pub touching: f64,
}

/// What a `--wide` scenario draws once: the pusher and the camera.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Look {
    pusher_radius_mm: u32,
    camera_height_m: f64,
    fov_deg: f64,
    resolution: [u32; 2],
    noise_std: f64,
}

impl Look {
    /// Draws the pusher and a camera that sees [`VIEW_HALF_M`] about the table's centre in
    /// both image directions: the field of view first, then the height from the lowest that
    /// this view allows.
    fn draw(w: &mut Rng) -> Self {
        let [r0, r1] = WIDE_PUSHER_RADIUS_MM;
        let pusher_radius_mm = r0 + w.below((r1 - r0 + 1) as usize) as u32;
        let fov_deg = round_to(w.range(WIDE_FOV_DEG[0], WIDE_FOV_DEG[1]), 1);
        let resolution = WIDE_RESOLUTIONS[w.below(WIDE_RESOLUTIONS.len())];
        let aspect = f64::from(resolution[1]) / f64::from(resolution[0]);
        let lowest = VIEW_HALF_M / ((0.5 * fov_deg).to_radians().tan() * aspect);
        // Rounded up to the centimetre, so the file's height still sees the square.
        let lowest = (lowest * 100.0).ceil() / 100.0;
        let [h0, h1] = WIDE_CAMERA_HEIGHT_M;
        let camera_height_m = round_to(w.range(h0.max(lowest), h1.max(lowest)), 2);
        let noise_std = round_to(w.range(WIDE_NOISE_STD[0], WIDE_NOISE_STD[1]), 1);
        Self {
            pusher_radius_mm,
            camera_height_m,
            fov_deg,
            resolution,
            noise_std,
        }
    }

    fn pusher_radius_m(&self) -> f64 {
        f64::from(self.pusher_radius_mm) / 1000.0
    }
}

/// A stream of scenario `k` of `seed` apart from [`stream`] (told apart by `salt`), so the box
/// count of a seed is the same with `--wide` and `--touching` as without.
fn side_stream(seed: u64, k: usize, salt: u64) -> Rng {
    let mut r = stream(seed, k);
    Rng::new(r.next_u64() ^ salt)
}

/// The stream of `--wide`'s draws.
fn wide_stream(seed: u64, k: usize) -> Rng {
    side_stream(seed, k, 0x3A1D_E000_7E57_0000)
}

/// The stream of `--touching`'s draws (apart from `--wide`'s, so the wide boxes of a scenario
/// that does not touch are the same whatever the fraction).
fn touch_stream(seed: u64, k: usize) -> Rng {
    side_stream(seed, k, 0x70C4_1260_0000_0000)
}

/// What a file says beyond its boxes with `--wide` or `--touching`.
#[derive(Debug, Clone, Copy)]
struct FileLook {
    widen: Widen,
    look: Option<Look>,
    touch: bool,
    clearance_m: f64,
}

/// A kind of support layout `slp gen --supports` draws from (the scenario key `support`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SupportDraw {
    /// `support = "uniform"`.
    Uniform,
    /// `support = "corners"`.
    Corners,
    /// `support = "ring"`.
    Ring,
    /// `support = "random:SEED"` with a drawn seed.
    Random,
}

impl std::fmt::Display for SupportDraw {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Uniform => "uniform",
            Self::Corners => "corners",
            Self::Ring => "ring",
            Self::Random => "random",
        })
    }
}

/// The `support` of each of `n` boxes of scenario `k` of `seed`, drawn from `kinds` by a stream
/// of its own (not the boxes' stream, so the boxes do not depend on it); `None` each without
/// kinds.
fn draw_supports(seed: u64, k: usize, n: usize, kinds: &[SupportDraw]) -> Vec<Option<SupportKind>> {
    if kinds.is_empty() {
        return vec![None; n];
    }
    let mut r = stream(seed, k);
    let mut rng = Rng::new(r.next_u64() ^ 0x5077_0A75_D4A3_0000);
    (0..n)
        .map(|_| {
            Some(match kinds[rng.below(kinds.len())] {
                SupportDraw::Uniform => SupportKind::Uniform,
                SupportDraw::Corners => SupportKind::Corners,
                SupportDraw::Ring => SupportKind::Ring,
                SupportDraw::Random => SupportKind::Random {
                    seed: rng.next_u64() >> 40,
                },
            })
        })
        .collect()
}

/// What to generate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GenConfig {
    /// Number of scenarios, at least 1.
    pub count: usize,
    /// Boxes per scenario.
    pub boxes: BoxRange,
    /// Generator seed.
    pub seed: u64,
    /// Hinges per scenario (a chain of `hinges + 1` boxes), at most [`MAX_HINGES`].
    pub hinges: usize,
}

/// Why `slp gen` failed.
#[non_exhaustive]
#[derive(Debug, thiserror::Error)]
pub enum GenError {
    /// `--count` is 0.
    #[error("--count must be at least 1, got {count}")]
    BadCount {
        /// The count asked for.
        count: usize,
    },
    /// `--boxes` outside `1..=8` or empty.
    #[error("--boxes must lie within 1..{MAX_BOXES} with min <= max, got {min}..{max}")]
    BadBoxes {
        /// Fewest boxes asked for.
        min: usize,
        /// Most boxes asked for.
        max: usize,
    },
    /// `--hinges` above [`MAX_HINGES`], or more than the fewest boxes allow.
    #[error(
        "--hinges {hinges} needs at most {MAX_HINGES} hinges and at least {} boxes in every scenario, got --boxes {min}..{max}",
        hinges.saturating_add(1)
    )]
    BadHinges {
        /// Hinges asked for.
        hinges: usize,
        /// Fewest boxes asked for.
        min: usize,
        /// Most boxes asked for.
        max: usize,
    },
    /// `--touching` with `--hinges`: the chain's members are placed by their hinges.
    #[error(
        "--touching {touching} cannot be used with --hinges {hinges}: the chain's members are placed by their hinges"
    )]
    TouchingHinged {
        /// The fraction asked for.
        touching: f64,
        /// Hinges asked for.
        hinges: usize,
    },
    /// `--touching` outside `[0, 1]`.
    #[error("--touching must be a fraction from 0 to 1, got {touching}")]
    BadTouching {
        /// The fraction asked for.
        touching: f64,
    },
    /// The arm model could not be built.
    #[error("robot model: {0}")]
    Model(#[from] slp_control::ModelError),
    /// No placement was found within the bounded attempts (too many boxes for the table).
    #[error(
        "scenario {name}: could not place {boxes} boxes with {CLEARANCE_M} m clearance in {attempts} attempts"
    )]
    NoRoom {
        /// The scenario's name.
        name: String,
        /// Its box count.
        boxes: usize,
        /// Attempts made.
        attempts: usize,
    },
    /// A file could not be written.
    #[error("cannot write {}: {source}", path.display())]
    Write {
        /// The path.
        path: PathBuf,
        /// What the OS said.
        #[source]
        source: std::io::Error,
    },
}

impl GenError {
    /// Whether the error is the flags' (exit status 2), not the generation's.
    #[must_use]
    pub fn is_bad_input(&self) -> bool {
        matches!(
            self,
            Self::BadCount { .. }
                | Self::BadBoxes { .. }
                | Self::BadHinges { .. }
                | Self::BadTouching { .. }
                | Self::TouchingHinged { .. }
        )
    }
}

/// Uniform in `lo..=hi` (the generated files' counts; the modulo is kept so that a seed gives
/// the same files as before).
fn int_in(rng: &mut Rng, lo: usize, hi: usize) -> usize {
    lo + (rng.next_u64() % (hi - lo + 1) as u64) as usize
}

/// The stream of scenario `k` of `seed`.
fn stream(seed: u64, k: usize) -> Rng {
    let mut r = Rng::new(seed ^ 0x5CE7_A410_0000_0000);
    let a = r.next_u64();
    Rng::new(a ^ (k as u64).wrapping_mul(0xD1B5_4A32_D192_ED03))
}

/// `v` with `decimals` decimals, exactly as the file's parser will read it back.
fn round_to(v: f64, decimals: usize) -> f64 {
    format!("{v:.decimals$}").parse().unwrap_or(v)
}

/// One generated box (rounded to what the file says).
#[derive(Debug, Clone, Copy)]
struct GenBox {
    size_m: [f64; 3],
    mass_kg: f64,
    friction: f64,
    start: PlanarPose,
    goal: PlanarPose,
}

/// A footprint as centre, half extents and heading.
#[derive(Debug, Clone, Copy)]
struct Rect {
    pose: PlanarPose,
    half: [f64; 2],
}

impl Rect {
    fn corners(&self, grow_m: f64) -> [[f64; 2]; 4] {
        let (hl, hb) = (self.half[0] + grow_m, self.half[1] + grow_m);
        [[hl, hb], [-hl, hb], [-hl, -hb], [hl, -hb]].map(|p| self.pose.transform_point(p))
    }
}

/// Separating-axis test: true when the convex quads (counter-clockwise) overlap.
fn quads_overlap(a: &[[f64; 2]; 4], b: &[[f64; 2]; 4]) -> bool {
    let project = |poly: &[[f64; 2]; 4], axis: [f64; 2]| {
        poly.iter()
            .map(|p| p[0] * axis[0] + p[1] * axis[1])
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), d| {
                (lo.min(d), hi.max(d))
            })
    };
    for poly in [a, b] {
        for k in 0..2 {
            let axis = [poly[k][1] - poly[k + 1][1], poly[k + 1][0] - poly[k][0]];
            let (amin, amax) = project(a, axis);
            let (bmin, bmax) = project(b, axis);
            if amax <= bmin || bmax <= amin {
                return false;
            }
        }
    }
    true
}

/// True when `a` and `b` are at least `clearance_m` apart. Conservative: `a` grown by the
/// clearance along its own axes contains every point within the clearance of `a`.
fn clear_of(a: &Rect, b: &Rect, clearance_m: f64) -> bool {
    !quads_overlap(&a.corners(clearance_m), &b.corners(0.0))
}

/// The generator's view of the arm: its reach with the scenario's pusher, that pusher's radius
/// and the clearance between footprints that lets it pass.
struct Arm {
    reach: IkReach,
    ring: Annulus,
    pusher_radius_m: f64,
    clearance_m: f64,
}

impl Arm {
    /// Whether a box of half extents `half` at `pose` can be pushed from each of its edges.
    fn pushable(&self, pose: &PlanarPose, half: [f64; 2]) -> bool {
        let d = pose.x_m.hypot(pose.y_m);
        let r = self.pusher_radius_m;
        let sweep = (half[0] + r + APPROACH_GAP_M)
            .hypot(half[1])
            .max(half[0].hypot(half[1] + r + APPROACH_GAP_M));
        if d - sweep < self.ring.inner_m + REACH_MARGIN_M
            || d + sweep > self.ring.outer_m - REACH_MARGIN_M
        {
            return false;
        }
        let (s, c) = pose.theta_rad.sin_cos();
        [[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]]
            .iter()
            .all(|e: &[f64; 2]| {
                let h = if e[0] != 0.0 { half[0] } else { half[1] };
                let contact = pose.transform_point([-e[0] * (h + r), -e[1] * (h + r)]);
                let dir = [c * e[0] - s * e[1], s * e[0] + c * e[1]];
                let at = |t: f64| [contact[0] + t * dir[0], contact[1] + t * dir[1]];
                self.reach
                    .reachable(&[at(-APPROACH_GAP_M), at(PUSH_PAST_CONTACT_M)])
            })
    }
}

fn table_bounds() -> [f64; 4] {
    [
        TABLE_CENTER_M[0] - 0.5 * TABLE_SIZE_M[0],
        TABLE_CENTER_M[0] + 0.5 * TABLE_SIZE_M[0],
        TABLE_CENTER_M[1] - 0.5 * TABLE_SIZE_M[1],
        TABLE_CENTER_M[1] + 0.5 * TABLE_SIZE_M[1],
    ]
}

fn on_table(r: &Rect) -> bool {
    let [x0, x1, y0, y1] = table_bounds();
    r.corners(TABLE_MARGIN_M)
        .iter()
        .all(|p| p[0] >= x0 && p[0] <= x1 && p[1] >= y0 && p[1] <= y1)
}

fn random_pose(rng: &mut Rng) -> PlanarPose {
    let [x0, x1, y0, y1] = table_bounds();
    PlanarPose::new(
        round_to(rng.range(x0, x1), 4),
        round_to(rng.range(y0, y1), 4),
        round_to(rng.range(-std::f64::consts::PI, std::f64::consts::PI), 4),
    )
}

/// Draws a pose for a box of half extents `half` that passes `fits`, or `None` after
/// [`PLACEMENT_TRIES`].
fn place(
    rng: &mut Rng,
    arm: &Arm,
    half: [f64; 2],
    fits: impl Fn(&Rect) -> bool,
) -> Option<PlanarPose> {
    (0..PLACEMENT_TRIES).find_map(|_| {
        let r = Rect {
            pose: random_pose(rng),
            half,
        };
        (on_table(&r) && fits(&r) && arm.pushable(&r.pose, half)).then_some(r.pose)
    })
}

/// Where a scenario's box properties and touching starts come from: without `--wide` and
/// `--touching` every draw is on the scenario's own stream, in the order the files have always
/// had; with either, those draws are on the scenario's stream of its own ([`wide_stream`]).
struct BoxDraws<'a> {
    /// `--wide`: sizes, heights, masses and frictions from the held-out ranges, on this stream.
    wide: Option<&'a mut Rng>,
    /// Box 1's start touches box 0's face to face, drawn on this stream.
    touch: Option<&'a mut Rng>,
}

/// Size, mass and friction of a free box, drawn from the ordinary ranges on `rng` (the order
/// of the draws is the files').
fn narrow_box(rng: &mut Rng) -> ([f64; 3], f64, f64) {
    let size_m = [
        round_to(rng.range(0.04, 0.12), 3),
        round_to(rng.range(0.04, 0.12), 3),
        round_to(rng.range(0.04, 0.06), 3),
    ];
    let mass_kg = round_to(rng.range(0.2, 0.6), 2);
    let friction = round_to(rng.range(0.2, 0.8), 2);
    (size_m, mass_kg, friction)
}

/// Size, mass and friction of a free box from the `--wide` ranges.
fn wide_box(w: &mut Rng) -> ([f64; 3], f64, f64) {
    let [s0, s1] = WIDE_SIZE_M;
    let [h0, h1] = WIDE_HEIGHT_M;
    let size_m = [
        round_to(w.range(s0, s1), 3),
        round_to(w.range(s0, s1), 3),
        round_to(w.range(h0, h1), 3),
    ];
    let (mass_kg, friction) = wide_mass_friction(w);
    (size_m, mass_kg, friction)
}

/// Mass and friction from the `--wide` ranges.
fn wide_mass_friction(w: &mut Rng) -> (f64, f64) {
    let [m0, m1] = WIDE_MASS_KG;
    let [f0, f1] = WIDE_FRICTION;
    (round_to(w.range(m0, m1), 2), round_to(w.range(f0, f1), 2))
}

/// A start for a box of half extents `half` touching `base`'s start face to face: a face of
/// `base` drawn, the box's heading `base`'s or a quarter turn from it, its face overlapping
/// `base`'s by at least half the shorter of the two, a gap of 0 to [`TOUCH_GAP_M`] drawn; kept
/// only when, as the file rounds it, the two footprints do not overlap and lie within
/// [`TOUCH_GAP_M`] of each other.
fn touching_start(w: &mut Rng, base: &GenBox, half: [f64; 2]) -> PlanarPose {
    let b = [0.5 * base.size_m[0], 0.5 * base.size_m[1]];
    let face = w.below(4);
    let quarter = w.below(2);
    let gap = w.range(0.0, TOUCH_GAP_M);
    // The box's half extents along `base`'s x and y.
    let e = if quarter == 0 {
        half
    } else {
        [half[1], half[0]]
    };
    // Along the face (k: the face's axis index), the centres may be offset by up to the sum of
    // the half lengths less the overlap kept.
    let along = |w: &mut Rng, k: usize| {
        let reach = b[k] + e[k] - b[k].min(e[k]);
        w.range(-reach, reach)
    };
    let local = match face {
        0 => [b[0] + gap + e[0], along(w, 1)],
        1 => [-(b[0] + gap + e[0]), along(w, 1)],
        2 => [along(w, 0), b[1] + gap + e[1]],
        _ => [along(w, 0), -(b[1] + gap + e[1])],
    };
    let p = base.start.transform_point(local);
    let theta = slp_hal::math::wrap_angle(
        base.start.theta_rad
            + if quarter == 0 {
                0.0
            } else {
                0.5 * std::f64::consts::PI
            },
    );
    PlanarPose::new(round_to(p[0], 4), round_to(p[1], 4), round_to(theta, 4))
}

/// Whether `a` and `b` touch as [`touching_start`] means it: no overlap, within
/// [`TOUCH_GAP_M`].
fn touching(a: &Rect, b: &Rect) -> bool {
    !quads_overlap(&a.corners(0.0), &b.corners(0.0))
        && quads_overlap(&a.corners(TOUCH_GAP_M), &b.corners(0.0))
}

/// One attempt at the boxes of a scenario with `n` boxes, the first ones `placed` already.
fn try_boxes(
    rng: &mut Rng,
    arm: &Arm,
    n: usize,
    placed: Vec<GenBox>,
    draws: &mut BoxDraws<'_>,
) -> Option<Vec<GenBox>> {
    let mut boxes: Vec<GenBox> = placed;
    let first = boxes.len();
    let rect = |b: &GenBox, pose: PlanarPose| Rect {
        pose,
        half: [0.5 * b.size_m[0], 0.5 * b.size_m[1]],
    };
    let clearance = arm.clearance_m;
    for i in first..n {
        let (size_m, mass_kg, friction) = match draws.wide.as_deref_mut() {
            Some(w) => wide_box(w),
            None => narrow_box(rng),
        };
        let half = [0.5 * size_m[0], 0.5 * size_m[1]];
        let start = match (i, draws.touch.as_deref_mut(), boxes.first()) {
            (1, Some(w), Some(base)) => {
                let base_rect = rect(base, base.start);
                (0..PLACEMENT_TRIES).find_map(|_| {
                    let r = Rect {
                        pose: touching_start(w, base, half),
                        half,
                    };
                    (touching(&base_rect, &r)
                        && on_table(&r)
                        && arm.pushable(&r.pose, half)
                        && clear_of(&r, &rect(base, base.goal), clearance))
                    .then_some(r.pose)
                })?
            }
            _ => place(rng, arm, half, |r| {
                boxes.iter().all(|o| {
                    clear_of(r, &rect(o, o.start), clearance)
                        && clear_of(r, &rect(o, o.goal), clearance)
                })
            })?,
        };
        let goal = place(rng, arm, half, |r| {
            (r.pose.x_m - start.x_m).hypot(r.pose.y_m - start.y_m) >= MIN_TRAVEL_M
                && boxes.iter().all(|o| {
                    clear_of(r, &rect(o, o.goal), clearance)
                        && clear_of(r, &rect(o, o.start), clearance)
                })
        })?;
        boxes.push(GenBox {
            size_m,
            mass_kg,
            friction,
            start,
            goal,
        });
    }
    Some(boxes)
}

/// A generated hinge: the two boxes and the anchor in the world at the start poses.
#[derive(Debug, Clone, Copy)]
struct GenHinge {
    boxes: [usize; 2],
    anchor_m: [f64; 2],
}

/// The pair of chain members `k`, `k + 1` (parameters do not matter for geometry).
fn chain_pair(sizes: &[[f64; 3]], anchors: &[[[f64; 2]; 2]], k: usize) -> Option<HingedPair> {
    let v = Viscous::new(1.0, 1e-3).ok()?;
    HingedPair::new(
        [
            BoxSize::new(sizes[k][0], sizes[k][1]),
            BoxSize::new(sizes[k + 1][0], sizes[k + 1][1]),
        ],
        anchors[k],
        [v, v],
    )
    .ok()
}

/// The members' poses of a chain from box 0's pose and the bends, rounded as the file writes
/// them (positions to 0.1 mm, headings to 1e-4 rad).
fn chain_poses(pairs: &[HingedPair], base: PlanarPose, bends: &[f64]) -> Vec<PlanarPose> {
    let mut exact = vec![base];
    for (pair, bend) in pairs.iter().zip(bends) {
        let last = exact[exact.len() - 1];
        exact.push(pair.other_pose(0, &last, *bend));
    }
    exact
        .into_iter()
        .map(|p| {
            PlanarPose::new(
                round_to(p.x_m, 4),
                round_to(p.y_m, 4),
                round_to(p.theta_rad, 4),
            )
        })
        .collect()
}

/// Draws a placement of the chain (box 0's pose and the bends) whose members are on the table,
/// pushable, [`CHAIN_MARGIN_M`] apart and pass `fits` (given the member index and footprint).
fn place_chain(
    rng: &mut Rng,
    arm: &Arm,
    pairs: &[HingedPair],
    ranges: &[(f64, f64)],
    halves: &[[f64; 2]],
    fits: impl Fn(usize, &Rect) -> bool,
) -> Option<Vec<PlanarPose>> {
    (0..PLACEMENT_TRIES).find_map(|_| {
        let base = random_pose(rng);
        let bends: Vec<f64> = ranges
            .iter()
            .map(|&(lo, hi)| round_to(rng.range(BEND_RANGE_USE * lo, BEND_RANGE_USE * hi), 4))
            .collect();
        let poses = chain_poses(pairs, base, &bends);
        let rects: Vec<Rect> = poses
            .iter()
            .zip(halves)
            .map(|(&pose, &half)| Rect { pose, half })
            .collect();
        let ok = rects.iter().enumerate().all(|(i, r)| {
            on_table(r)
                && arm.pushable(&r.pose, r.half)
                && fits(i, r)
                && rects[..i].iter().all(|o| clear_of(o, r, CHAIN_MARGIN_M))
        });
        ok.then_some(poses)
    })
}

/// One attempt at a hinged chain of `hinges + 1` boxes: the boxes (start and goal from the
/// articulated placement) and the hinges.
fn try_chain(
    rng: &mut Rng,
    arm: &Arm,
    hinges: usize,
    wide: Option<&mut Rng>,
) -> Option<(Vec<GenBox>, Vec<GenHinge>)> {
    let n = hinges + 1;
    let mut sizes = Vec::with_capacity(n);
    let mut masses = Vec::with_capacity(n);
    for _ in 0..n {
        sizes.push([
            round_to(rng.range(0.06, 0.10), 3),
            round_to(rng.range(0.04, 0.07), 3),
            round_to(rng.range(0.04, 0.06), 3),
        ]);
        masses.push((
            round_to(rng.range(0.2, 0.6), 2),
            round_to(rng.range(0.2, 0.8), 2),
        ));
    }
    // `--wide` redraws what the hinge geometry does not fix: heights, masses, frictions.
    if let Some(w) = wide {
        let [h0, h1] = WIDE_HEIGHT_M;
        for (size, mass) in sizes.iter_mut().zip(masses.iter_mut()) {
            size[2] = round_to(w.range(h0, h1), 3);
            *mass = wide_mass_friction(w);
        }
    }
    let anchors: Vec<[[f64; 2]; 2]> = (0..hinges)
        .map(|k| {
            let y = round_to(rng.range(-0.01, 0.01), 3);
            [
                [0.5 * sizes[k][0] - HINGE_INSET_M, y],
                [-(0.5 * sizes[k + 1][0] + HINGE_GAP_M + HINGE_INSET_M), y],
            ]
        })
        .collect();
    let pairs: Vec<HingedPair> = (0..hinges)
        .map(|k| chain_pair(&sizes, &anchors, k))
        .collect::<Option<_>>()?;
    let ranges: Vec<(f64, f64)> = pairs
        .iter()
        .map(|p| match p.bend_range(0.0, CHAIN_MARGIN_M).ok()? {
            BendRange::Limited { lo_rad, hi_rad } => Some((lo_rad, hi_rad)),
            BendRange::Free => Some((-std::f64::consts::PI, std::f64::consts::PI)),
        })
        .collect::<Option<_>>()?;
    let halves: Vec<[f64; 2]> = sizes.iter().map(|s| [0.5 * s[0], 0.5 * s[1]]).collect();
    let starts = place_chain(rng, arm, &pairs, &ranges, &halves, |_, _| true)?;
    let start_rects: Vec<Rect> = starts
        .iter()
        .zip(&halves)
        .map(|(&pose, &half)| Rect { pose, half })
        .collect();
    let goals = place_chain(rng, arm, &pairs, &ranges, &halves, |i, r| {
        let s = &starts[i];
        (r.pose.x_m - s.x_m).hypot(r.pose.y_m - s.y_m) >= MIN_TRAVEL_M
            && start_rects
                .iter()
                .enumerate()
                .all(|(j, o)| j == i || clear_of(r, o, arm.clearance_m))
    })?;
    let boxes = (0..n)
        .map(|i| GenBox {
            size_m: sizes[i],
            mass_kg: masses[i].0,
            friction: masses[i].1,
            start: starts[i],
            goal: goals[i],
        })
        .collect();
    let hinges = (0..hinges)
        .map(|k| {
            let a = starts[k].transform_point(anchors[k][0]);
            GenHinge {
                boxes: [k, k + 1],
                anchor_m: [round_to(a[0], 4), round_to(a[1], 4)],
            }
        })
        .collect();
    Some((boxes, hinges))
}

/// Formats a number as the file writes it: shortest round-trip form, always with a decimal
/// point (TOML needs one for a float).
fn num(v: f64) -> String {
    let s = format!("{v}");
    if s.contains('.') || s.contains('e') || s.contains("inf") || s.contains("nan") {
        s
    } else {
        format!("{s}.0")
    }
}

fn triple(v: [f64; 3]) -> String {
    format!("[{}, {}, {}]", num(v[0]), num(v[1]), num(v[2]))
}

/// The scenario file of `boxes`.
#[allow(clippy::too_many_arguments)]
fn to_toml(
    cfg: &GenConfig,
    k: usize,
    name: &str,
    ring: &Annulus,
    boxes: &[GenBox],
    hinges: &[GenHinge],
    kinds: &[SupportDraw],
    supports: &[Option<SupportKind>],
    file: &FileLook,
) -> String {
    let mut t = String::new();
    let hinge_flag = if cfg.hinges > 0 {
        format!(" --hinges {}", cfg.hinges)
    } else {
        String::new()
    };
    let supports_flag = if kinds.is_empty() {
        String::new()
    } else {
        let list: Vec<String> = kinds.iter().map(ToString::to_string).collect();
        format!(" --supports {}", list.join(","))
    };
    let wide_flag = if file.widen.wide { " --wide" } else { "" };
    let touching_flag = if file.widen.touching > 0.0 {
        format!(" --touching {}", file.widen.touching)
    } else {
        String::new()
    };
    // Writing to a String cannot fail.
    let _ = writeln!(
        t,
        "# Generated by `slp gen --count {} --boxes {} --seed {}{hinge_flag}{supports_flag}{wide_flag}{touching_flag}`: scenario {k} (0-based) of that run.",
        cfg.count, cfg.boxes, cfg.seed
    );
    let _ = writeln!(
        t,
        "# {} random boxes; footprints {} m apart at start, at goal and goal-to-start, \
         {TABLE_MARGIN_M} m inside the table;",
        boxes.len(),
        file.clearance_m
    );
    let _ = writeln!(
        t,
        "# every pose inside the arm's reach ring [{:.3}, {:.3}] m (IK at push height) with {REACH_MARGIN_M} m",
        ring.inner_m, ring.outer_m
    );
    let _ = writeln!(
        t,
        "# margin and pushable from all four edges by IK; goals at least {MIN_TRAVEL_M} m from starts."
    );
    if !hinges.is_empty() {
        let _ = writeln!(
            t,
            "# Boxes 0..={} are a hinged chain (anchor {HINGE_INSET_M} m inside box k's +x face, faces \
             {HINGE_GAP_M} m apart); bends within {BEND_RANGE_USE} of the free range.",
            hinges.len()
        );
    }
    if file.touch {
        let _ = writeln!(
            t,
            "# Box 1 starts touching box 0 face to face (at most {TOUCH_GAP_M} m apart)."
        );
    }
    let _ = writeln!(t, "name = \"{name}\"");
    let mut r = stream(cfg.seed, k);
    let _ = writeln!(t, "seed = {}", r.next_u64() >> 33);
    let _ = writeln!(t);
    let _ = writeln!(t, "[table]");
    let _ = writeln!(
        t,
        "center = [{}, {}]",
        num(TABLE_CENTER_M[0]),
        num(TABLE_CENTER_M[1])
    );
    let _ = writeln!(
        t,
        "size = [{}, {}]",
        num(TABLE_SIZE_M[0]),
        num(TABLE_SIZE_M[1])
    );
    let _ = writeln!(t);
    let _ = writeln!(t, "[camera]");
    match &file.look {
        None => {
            let _ = writeln!(t, "height = 1.2");
            let _ = writeln!(t, "resolution = [640, 480]");
            let _ = writeln!(t, "fov_deg = 60.0");
            let _ = writeln!(t, "noise_std = 2.0");
        }
        Some(l) => {
            let _ = writeln!(t, "height = {}", num(l.camera_height_m));
            let _ = writeln!(t, "resolution = [{}, {}]", l.resolution[0], l.resolution[1]);
            let _ = writeln!(t, "fov_deg = {}", num(l.fov_deg));
            let _ = writeln!(t, "noise_std = {}", num(l.noise_std));
        }
    }
    let _ = writeln!(t);
    let _ = writeln!(t, "[pusher]");
    let radius_m = file.look.map_or(PUSHER_RADIUS_M, |l| l.pusher_radius_m());
    let _ = writeln!(t, "radius = {}", num(radius_m));
    for (i, b) in boxes.iter().enumerate() {
        let _ = writeln!(t);
        let _ = writeln!(t, "[[box]]                       # box {i}");
        let _ = writeln!(t, "size = {}", triple(b.size_m));
        let _ = writeln!(t, "mass = {}", num(b.mass_kg));
        let _ = writeln!(t, "friction = {}", num(b.friction));
        let pose = |p: &PlanarPose| triple([p.x_m, p.y_m, p.theta_rad]);
        let _ = writeln!(t, "start = {}", pose(&b.start));
        let _ = writeln!(t, "goal = {}", pose(&b.goal));
        if let Some(Some(kind)) = supports.get(i) {
            let _ = writeln!(t, "support = \"{kind}\"");
        }
    }
    for h in hinges {
        let _ = writeln!(t);
        let _ = writeln!(t, "[[hinge]]");
        let _ = writeln!(t, "boxes = [{}, {}]", h.boxes[0], h.boxes[1]);
        let _ = writeln!(
            t,
            "anchor = [{}, {}]",
            num(h.anchor_m[0]),
            num(h.anchor_m[1])
        );
    }
    let _ = writeln!(t);
    let _ = writeln!(t, "[goal_tolerance]");
    let _ = writeln!(t, "position = 0.01");
    let _ = writeln!(t, "angle = 0.087");
    let _ = writeln!(t);
    let _ = writeln!(t, "[limits]");
    let _ = writeln!(t, "max_pushes = {}", 20 * boxes.len());
    t
}

/// The file name (without directory and extension) of scenario `k` of `seed`.
#[must_use]
pub fn scenario_name(seed: u64, k: usize) -> String {
    format!("gen-{seed}-{k}")
}

/// Generates the scenarios of `cfg`: `(name, TOML text)` for `k = 0..count`, each parsed and
/// validated with [`Scenario::from_toml_str`]. No box has a `support` key.
///
/// # Errors
/// [`GenError::BadCount`], [`GenError::BadBoxes`] or [`GenError::BadHinges`] for a bad
/// configuration,
/// [`GenError::Model`] when the arm model cannot be built, [`GenError::NoRoom`] when a
/// scenario's boxes cannot be placed within the bounded attempts.
pub fn generate(cfg: &GenConfig) -> Result<Vec<(String, String)>, GenError> {
    generate_with_supports(cfg, &[])
}

/// [`generate`], each box's `support` drawn uniformly from `kinds` (none when empty: then the
/// files are [`generate`]'s). The boxes, poses and hinges do not depend on `kinds`.
///
/// # Errors
/// As [`generate`].
pub fn generate_with_supports(
    cfg: &GenConfig,
    kinds: &[SupportDraw],
) -> Result<Vec<(String, String)>, GenError> {
    generate_with(cfg, kinds, Widen::default())
}

/// The arm of a pusher: `None` the ordinary one ([`PUSHER_RADIUS_M`], [`CLEARANCE_M`]), else
/// a `--wide` radius in millimetres (the clearance at least the pusher's diameter).
fn arm_for(radius_mm: Option<u32>, seed: u64) -> Result<Arm, GenError> {
    let (pusher_radius_m, clearance_m) = match radius_mm {
        None => (PUSHER_RADIUS_M, CLEARANCE_M),
        Some(mm) => {
            let r = f64::from(mm) / 1000.0;
            (r, CLEARANCE_M.max(2.0 * r))
        }
    };
    let model = RobotModel::lwa3()?.with_pusher_radius(pusher_radius_m)?;
    let reach = IkReach::new(&model, seed);
    let ring = reach_ring(&reach, &RING_HEADINGS_RAD);
    Ok(Arm {
        reach,
        ring,
        pusher_radius_m,
        clearance_m,
    })
}

/// [`generate_with_supports`] with the draws of `widen` (`--wide`, `--touching`). With neither
/// the files are [`generate_with_supports`]'s byte for byte. With either, the box count of
/// each scenario is the same seed's; what `--wide` draws (the boxes' sizes, masses and
/// frictions, the pusher, the camera) and the touching start come from a stream of their own,
/// and the poses, drawn from the scenario's stream around the new boxes, differ from the
/// ordinary files'. Every pose is pushable with the scenario's own pusher, and footprints keep
/// at least its diameter apart.
///
/// # Errors
/// As [`generate`]; [`GenError::BadTouching`] for a fraction outside `[0, 1]` and
/// [`GenError::TouchingHinged`] for touching boxes with hinges.
pub fn generate_with(
    cfg: &GenConfig,
    kinds: &[SupportDraw],
    widen: Widen,
) -> Result<Vec<(String, String)>, GenError> {
    if cfg.count == 0 {
        return Err(GenError::BadCount { count: cfg.count });
    }
    let BoxRange { min, max } = cfg.boxes;
    if min == 0 || max > MAX_BOXES || min > max {
        return Err(GenError::BadBoxes { min, max });
    }
    if cfg.hinges > MAX_HINGES || (cfg.hinges > 0 && min < cfg.hinges + 1) {
        return Err(GenError::BadHinges {
            hinges: cfg.hinges,
            min,
            max,
        });
    }
    if !(0.0..=1.0).contains(&widen.touching) {
        return Err(GenError::BadTouching {
            touching: widen.touching,
        });
    }
    if widen.touching > 0.0 && cfg.hinges > 0 {
        return Err(GenError::TouchingHinged {
            touching: widen.touching,
            hinges: cfg.hinges,
        });
    }
    // One arm per pusher radius, built when a scenario first needs it.
    let mut arms: std::collections::BTreeMap<Option<u32>, Arm> = std::collections::BTreeMap::new();
    let mut out = Vec::with_capacity(cfg.count);
    for k in 0..cfg.count {
        let name = scenario_name(cfg.seed, k);
        let mut rng = stream(cfg.seed, k);
        // The first draw is the file's `seed` (see `to_toml`); the boxes use the rest.
        rng.next_u64();
        let n = int_in(&mut rng, min, max);
        let mut wide_rng = wide_stream(cfg.seed, k);
        let look = widen.wide.then(|| Look::draw(&mut wide_rng));
        let mut touch_rng = (widen.touching > 0.0).then(|| touch_stream(cfg.seed, k));
        let touch = match touch_rng.as_mut() {
            Some(t) => n >= 2 && t.next_f64() < widen.touching,
            None => false,
        };
        let key = look.map(|l| l.pusher_radius_mm);
        let arm = match arms.entry(key) {
            std::collections::btree_map::Entry::Occupied(e) => e.into_mut(),
            std::collections::btree_map::Entry::Vacant(e) => e.insert(arm_for(key, cfg.seed)?),
        };
        let file = FileLook {
            widen,
            look,
            touch,
            clearance_m: arm.clearance_m,
        };
        let text = (0..SCENARIO_ATTEMPTS).find_map(|_| {
            let (chain, hinges) = if cfg.hinges > 0 {
                try_chain(
                    &mut rng,
                    arm,
                    cfg.hinges,
                    widen.wide.then_some(&mut wide_rng),
                )?
            } else {
                (Vec::new(), Vec::new())
            };
            let mut draws = BoxDraws {
                wide: widen.wide.then_some(&mut wide_rng),
                touch: if touch { touch_rng.as_mut() } else { None },
            };
            let boxes = try_boxes(&mut rng, arm, n, chain, &mut draws)?;
            let supports = draw_supports(cfg.seed, k, boxes.len(), kinds);
            let text = to_toml(
                cfg, k, &name, &arm.ring, &boxes, &hinges, kinds, &supports, &file,
            );
            Scenario::from_toml_str(&text, &name).ok().map(|_| text)
        });
        match text {
            Some(text) => out.push((name, text)),
            None => {
                return Err(GenError::NoRoom {
                    name,
                    boxes: n,
                    attempts: SCENARIO_ATTEMPTS,
                });
            }
        }
    }
    Ok(out)
}

/// Writes the generated scenarios into `dir` (created if missing) as `<name>.toml`; the paths
/// written.
///
/// # Errors
/// [`GenError::Write`] when the directory or a file cannot be written.
pub fn write_all(dir: &Path, scenarios: &[(String, String)]) -> Result<Vec<PathBuf>, GenError> {
    std::fs::create_dir_all(dir).map_err(|source| GenError::Write {
        path: dir.to_owned(),
        source,
    })?;
    scenarios
        .iter()
        .map(|(name, text)| {
            let path = dir.join(format!("{name}.toml"));
            std::fs::write(&path, text).map_err(|source| GenError::Write {
                path: path.clone(),
                source,
            })?;
            Ok(path)
        })
        .collect()
}

/// `slp gen`: generates and writes the files, printing each path on stdout. Exit status 0, 2
/// for bad flags (naming the flag), 3 when generation or writing fails.
#[must_use]
pub fn run(args: &GenArgs) -> ExitCode {
    let cfg = GenConfig {
        count: usize::try_from(args.count).unwrap_or(usize::MAX),
        boxes: args.boxes,
        seed: args.seed,
        hinges: args.hinges,
    };
    let widen = Widen {
        wide: args.wide,
        touching: args.touching,
    };
    let scenarios = match generate_with(&cfg, &args.supports, widen) {
        Ok(s) => s,
        Err(e) if e.is_bad_input() => {
            eprintln!("error: {e}");
            return ExitCode::from(EXIT_BAD_INPUT);
        }
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(EXIT_FAULT);
        }
    };
    match write_all(&args.out, &scenarios) {
        Ok(paths) => {
            for p in paths {
                println!("{}", p.display());
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(EXIT_FAULT)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(seed: u64, hinges: usize) -> GenConfig {
        GenConfig {
            count: 6,
            boxes: BoxRange { min: 2, max: 4 },
            seed,
            hinges,
        }
    }

    /// The file without its `support` lines and header comments.
    fn without_supports(t: &str) -> String {
        t.lines()
            .filter(|l| !l.starts_with('#') && !l.starts_with("support = "))
            .collect::<Vec<_>>()
            .join("\n")
    }

    #[test]
    fn without_supports_the_files_have_no_support_key() {
        let plain = generate(&cfg(5, 0)).unwrap();
        assert_eq!(plain, generate_with_supports(&cfg(5, 0), &[]).unwrap());
        for (_, text) in &plain {
            assert!(!text.contains("support"), "{text}");
            assert!(!text.contains("--supports"), "{text}");
        }
    }

    #[test]
    fn supports_are_drawn_per_box_without_moving_the_boxes() {
        let kinds = [
            SupportDraw::Uniform,
            SupportDraw::Corners,
            SupportDraw::Ring,
            SupportDraw::Random,
        ];
        let mut seen = [0usize; 4];
        for hinges in [0, 1] {
            let c = cfg(7, hinges);
            let plain = generate(&c).unwrap();
            let drawn = generate_with_supports(&c, &kinds).unwrap();
            assert_eq!(drawn, generate_with_supports(&c, &kinds).unwrap());
            for ((name, p), (name_d, d)) in plain.iter().zip(&drawn) {
                assert_eq!(name, name_d);
                assert_eq!(without_supports(p), without_supports(d), "{d}");
                assert!(d.contains("--supports uniform,corners,ring,random"), "{d}");
                let s = Scenario::from_toml_str(d, name).unwrap();
                let lines = d.lines().filter(|l| l.starts_with("support = ")).count();
                assert_eq!(lines, s.boxes.len(), "every box has the key: {d}");
                for b in &s.boxes {
                    let i = match b.support {
                        SupportKind::Uniform => 0,
                        SupportKind::Corners => 1,
                        SupportKind::Ring => 2,
                        SupportKind::Random { .. } => 3,
                    };
                    seen[i] += 1;
                }
            }
        }
        assert!(seen.iter().all(|&n| n > 0), "{seen:?}");
        // A list of one kind gives every box that kind.
        for (_, d) in generate_with_supports(&cfg(7, 0), &[SupportDraw::Corners]).unwrap() {
            let s = Scenario::from_toml_str(&d, "x").unwrap();
            assert!(s.boxes.iter().all(|b| b.support == SupportKind::Corners));
        }
    }
}
