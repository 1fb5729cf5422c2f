//! The boxes of a lab scenario file matched to the boxes the camera sees at the first look.
//!
//! On a lab table the boxes' start poses are not known: a lab file gives each box's size and,
//! optionally, a rough start position. [`match_boxes`] pairs each file box with one detection of
//! a frame, so that the caller can label the detections (the [`crate::Labeller`]'s rough
//! positions are then the matched detections' centres).
//!
//! A pairing is *feasible* when the footprint fits (orientation-free: the sorted sides are
//! compared, so a box seen turned by 90 degrees fits), the height fits when it is compared and
//! measured, and the centre is near the file's start when the file gives one
//! ([`refusals`] says why a pairing is not feasible). The match succeeds when exactly one
//! one-to-one assignment of the file's boxes to the detections is feasible. It fails, saying
//! which boxes and why, when none is (a box no detection fits, or several boxes that only fit
//! fewer detections between them) and when several are (boxes that could trade detections).
//!
//! The search is exact and polynomial, not an enumeration: a maximum bipartite matching
//! (augmenting paths, O(n^3) for n boxes) finds an assignment or the boxes that crowd too few
//! detections (Hall's condition, read off the failed augmenting search), and a second
//! assignment exists exactly when the first has an alternating cycle: boxes that can each take
//! the next one's detection. The shortest such cycle (a breadth-first search from each box,
//! O(n^3)) names the fewest boxes that swap. There is no bound on the number of boxes beyond
//! that cost; a table holds a handful.

use std::fmt::Write as _;

/// A box the camera saw, as the matcher needs it.
///
/// # Frames
/// World frame, metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SeenBox {
    /// Centre of the footprint, world `(x, y)`.
    pub centre_m: [f64; 2],
    /// One side of the footprint (the longer by convention; the matcher sorts them).
    pub length_m: f64,
    /// The other side.
    pub width_m: f64,
    /// The measured height; `None` when it was not measured (a plane map placed the box, or a
    /// split placed it at an assumed height).
    pub height_m: Option<f64>,
    /// It came from a split of touching boxes: a side of it was not seen, so its footprint gets
    /// the looser [`MatchConfig::split_size_tolerance_m`].
    pub split: bool,
}

impl SeenBox {
    /// A detection of footprint `length_m` x `width_m` centred at `centre_m`, its height not
    /// measured and not from a split.
    #[must_use]
    pub fn footprint(centre_m: [f64; 2], length_m: f64, width_m: f64) -> Self {
        Self {
            centre_m,
            length_m,
            width_m,
            height_m: None,
            split: false,
        }
    }

    /// The footprint's sides, longer first.
    fn sides_m(&self) -> [f64; 2] {
        sorted(self.length_m, self.width_m)
    }
}

/// A box of the lab scenario file: what the lab knows of it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FileBox {
    /// `[length, width, height]`, metres; length and width in either order.
    pub size_m: [f64; 3],
    /// The rough start position, world `(x, y)` in metres, where the file gives one.
    pub start_m: Option<[f64; 2]>,
}

impl FileBox {
    /// The footprint's sides, longer first.
    fn sides_m(&self) -> [f64; 2] {
        sorted(self.size_m[0], self.size_m[1])
    }
}

fn sorted(a: f64, b: f64) -> [f64; 2] {
    if a >= b { [a, b] } else { [b, a] }
}

/// Tolerances of [`match_boxes`].
///
/// The defaults come from what perception measures on the simulator's frames
/// (`cargo test -p slp-perception --test sim_accuracy -- builtin blurred bent --nocapture`,
/// about 2.2 mm per pixel): the 3D fit's footprint sides are within 0.1-2 mm of the truth on
/// boxes seen apart and 2.7-3.3 mm where a neighbour hides the side faces (the fit then takes its
/// prior height); the plane map's (no height) within 0.6-4.5 mm, the most on the 12 cm box: a
/// top face above the calibration plane looks larger by `H / (H - h)`, 2.6 % for a 5 cm box
/// calibrated at 2 cm under a camera 1.2 m up, more for taller boxes and lower cameras. Edge
/// errors are absolute and scale errors relative, so a side's tolerance is their sum; a lab
/// camera's edges and a ruler's measure of the box add to both.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MatchConfig {
    /// Absolute part of a footprint side's tolerance, metres. Default 0.004 (the sim's worst
    /// 3D side error, 3.3 mm, and a millimetre for the ruler).
    pub size_tolerance_m: f64,
    /// Relative part of a footprint side's tolerance, a fraction of the file's side. Default
    /// 0.03 (the plane map's perspective scale; 4 + 2.4 = 6.4 mm on an 8 cm side).
    pub size_tolerance_rel: f64,
    /// Absolute part for a split detection's sides, metres (the relative part is the same).
    /// Default 0.008: a side against a neighbour is not seen, and a split box of touching
    /// boxes was measured up to 3.3 mm off where a box seen apart is within 2 mm.
    pub split_size_tolerance_m: f64,
    /// Whether a measured height is compared with the file's. Default `false`: the 3D fit's
    /// height was up to 10 mm off even where a side face constrained it, and where none showed
    /// it is the fit's prior (5 cm), which a [`crate::PerceivedBox`] does not tell apart; turn it on
    /// when the detections carry only observed heights.
    pub compare_heights: bool,
    /// Tolerance of a compared height, metres. Default 0.015 (the 10 mm above and a margin).
    pub height_tolerance_m: f64,
    /// A detection fits a box whose file gives a start only within this distance of it,
    /// metres. Default 0.10: the labeller's first gate ([`crate::pipeline::LabelConfig::first_gate_m`]), the
    /// distance within which a box takes a label by its rough position.
    pub start_tolerance_m: f64,
}

impl Default for MatchConfig {
    fn default() -> Self {
        Self {
            size_tolerance_m: 0.004,
            size_tolerance_rel: 0.03,
            split_size_tolerance_m: 0.008,
            compare_heights: false,
            height_tolerance_m: 0.015,
            start_tolerance_m: 0.10,
        }
    }
}

impl MatchConfig {
    /// The tolerance of a footprint side of `side_m` in the file, metres, for a detection
    /// that came from a split or not.
    #[must_use]
    pub fn side_tolerance_m(&self, side_m: f64, split: bool) -> f64 {
        let abs = if split {
            self.split_size_tolerance_m
        } else {
            self.size_tolerance_m
        };
        abs + self.size_tolerance_rel * side_m
    }

    fn validate(&self) -> Result<(), MatchError> {
        let positive = "a finite number above 0";
        for (field, value, why, zero_ok) in [
            ("size_tolerance_m", self.size_tolerance_m, positive, false),
            (
                "size_tolerance_rel",
                self.size_tolerance_rel,
                "a finite number of 0 or more",
                true,
            ),
            (
                "split_size_tolerance_m",
                self.split_size_tolerance_m,
                positive,
                false,
            ),
            (
                "height_tolerance_m",
                self.height_tolerance_m,
                positive,
                false,
            ),
            ("start_tolerance_m", self.start_tolerance_m, positive, false),
        ] {
            if !(value.is_finite() && (value > 0.0 || (zero_ok && value == 0.0))) {
                return Err(MatchError::BadConfig { field, value, why });
            }
        }
        Ok(())
    }
}

/// Which footprint side a [`Refusal::Side`] is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// The longer side.
    Length,
    /// The shorter side.
    Width,
}

/// Why a detection does not fit a file box.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Refusal {
    /// A footprint side (the sides sorted, longer first) is off the file's by more than its
    /// tolerance.
    #[error(
        "its {} is {} mm against the file's {} mm (tolerance {} mm)",
        side_name(*.side), mm(*.seen_m), mm(*.file_m), mm(*.tolerance_m)
    )]
    Side {
        /// Which side.
        side: Side,
        /// Measured, metres.
        seen_m: f64,
        /// The file's, metres.
        file_m: f64,
        /// Its tolerance, metres.
        tolerance_m: f64,
    },
    /// The measured height is off the file's by more than the tolerance.
    #[error(
        "its height is {} mm against the file's {} mm (tolerance {} mm)",
        mm(*.seen_m), mm(*.file_m), mm(*.tolerance_m)
    )]
    Height {
        /// Measured, metres.
        seen_m: f64,
        /// The file's, metres.
        file_m: f64,
        /// The tolerance, metres.
        tolerance_m: f64,
    },
    /// The centre is farther from the file's start than the tolerance.
    #[error(
        "its centre is {} mm from the file's start (tolerance {} mm)",
        mm(*.distance_m), mm(*.tolerance_m)
    )]
    Start {
        /// Centre to start, metres.
        distance_m: f64,
        /// The tolerance, metres.
        tolerance_m: f64,
    },
}

impl Refusal {
    /// How far past its tolerance: the difference over the tolerance (above 1: refused).
    fn ratio(&self) -> f64 {
        match *self {
            Self::Side {
                seen_m,
                file_m,
                tolerance_m,
                ..
            }
            | Self::Height {
                seen_m,
                file_m,
                tolerance_m,
            } => (seen_m - file_m).abs() / tolerance_m,
            Self::Start {
                distance_m,
                tolerance_m,
            } => distance_m / tolerance_m,
        }
    }
}

fn side_name(side: Side) -> &'static str {
    match side {
        Side::Length => "length",
        Side::Width => "width",
    }
}

/// Why `seen` does not fit `file` under `cfg`: empty when the pairing is feasible. Every
/// criterion is checked (not only the first that fails), so that an error can name them all.
/// Inputs are taken as they are; [`match_boxes`] checks them first.
#[must_use]
pub fn refusals(seen: &SeenBox, file: &FileBox, cfg: &MatchConfig) -> Vec<Refusal> {
    let mut out = Vec::new();
    for ((side, s), f) in [Side::Length, Side::Width]
        .into_iter()
        .zip(seen.sides_m())
        .zip(file.sides_m())
    {
        let tolerance_m = cfg.side_tolerance_m(f, seen.split);
        if !within((s - f).abs(), tolerance_m) {
            out.push(Refusal::Side {
                side,
                seen_m: s,
                file_m: f,
                tolerance_m,
            });
        }
    }
    if cfg.compare_heights
        && let Some(h) = seen.height_m
        && !within((h - file.size_m[2]).abs(), cfg.height_tolerance_m)
    {
        out.push(Refusal::Height {
            seen_m: h,
            file_m: file.size_m[2],
            tolerance_m: cfg.height_tolerance_m,
        });
    }
    if let Some([x, y]) = file.start_m {
        let distance_m = (seen.centre_m[0] - x).hypot(seen.centre_m[1] - y);
        if !within(distance_m, cfg.start_tolerance_m) {
            out.push(Refusal::Start {
                distance_m,
                tolerance_m: cfg.start_tolerance_m,
            });
        }
    }
    out
}

/// `difference <= tolerance`, false for NaN: an unknown difference is no fit.
fn within(difference: f64, tolerance: f64) -> bool {
    difference <= tolerance
}

/// Why the file's boxes cannot be matched to a frame's detections. Box indices are the file's
/// (0-based, in file order, as the scenario's box ids); detection indices are positions in the
/// slice given to [`match_boxes`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum MatchError {
    /// A tolerance cannot be used.
    #[error("lab match config `{field}` = {value} is out of range (must be {why})")]
    BadConfig {
        /// Field name.
        field: &'static str,
        /// Its value.
        value: f64,
        /// The allowed range.
        why: &'static str,
    },
    /// An input value is NaN, infinite, or a size that is not positive.
    #[error("{what} {index}: {field} is {value}, not {why}")]
    BadValue {
        /// `"detection"` or `"file box"`.
        what: &'static str,
        /// Its index.
        index: usize,
        /// Which value.
        field: &'static str,
        /// The value.
        value: f64,
        /// What it must be.
        why: &'static str,
    },
    /// The camera sees fewer boxes than the file lists.
    #[error(
        "the camera sees {} but the file has {}; {}",
        boxes(*.seen), boxes(*.expected), describe_unseen(.unseen)
    )]
    TooFewDetections {
        /// Detections.
        seen: usize,
        /// File boxes.
        expected: usize,
        /// The file boxes no detection fits, with their index.
        unseen: Vec<(usize, FileBox)>,
    },
    /// The camera sees more boxes than the file lists.
    #[error(
        "the camera sees {} but the file has {}; {}",
        boxes(*.seen), boxes(*.expected), describe_extra(.extra)
    )]
    TooManyDetections {
        /// Detections.
        seen: usize,
        /// File boxes.
        expected: usize,
        /// The detections that fit no file box, with their index.
        extra: Vec<(usize, SeenBox)>,
    },
    /// A file box fits no detection.
    #[error(
        "box {index} ({}) fits no detection: the nearest, detection {nearest} ({}), is refused: {}",
        file_size(.file), seen_size(.nearest_box), join_refusals(.refusals)
    )]
    Unplaceable {
        /// The file box.
        index: usize,
        /// Its entry.
        file: FileBox,
        /// The detection nearest to fitting it.
        nearest: usize,
        /// That detection.
        nearest_box: Box<SeenBox>,
        /// Why it does not fit (not empty).
        refusals: Vec<Refusal>,
    },
    /// Some file boxes fit fewer detections between them than they are.
    #[error(
        "{} fit only {} between them; detection {left} ({}) is left over: {}",
        list("box", "boxes", .boxes), list("detection", "detections", .detections),
        seen_size(.left_box), describe_left(*.nearest, .refusals)
    )]
    Crowded {
        /// The boxes, in file order.
        boxes: Vec<usize>,
        /// The detections they fit, one fewer than the boxes, in order.
        detections: Vec<usize>,
        /// A detection none of them takes.
        left: usize,
        /// That detection.
        left_box: Box<SeenBox>,
        /// The box of `boxes` nearest to fitting it.
        nearest: usize,
        /// Why it does not fit that box (not empty).
        refusals: Vec<Refusal>,
    },
    /// More than one assignment is feasible: these boxes can trade detections.
    #[error(
        "{} could trade {}: {why}",
        list("box", "boxes", .boxes), list("detection", "detections", .detections)
    )]
    Ambiguous {
        /// The boxes that swap between two feasible assignments, in file order.
        boxes: Vec<usize>,
        /// The detections they trade, in order.
        detections: Vec<usize>,
        /// Why they cannot be told apart, and what would tell them apart.
        why: String,
    },
}

impl slp_hal::Error for MatchError {
    fn kind(&self) -> slp_hal::ErrorKind {
        use slp_hal::ErrorKind;
        match self {
            Self::BadConfig { .. } => ErrorKind::Configuration,
            Self::BadValue { value, .. } if !value.is_finite() => ErrorKind::NotANumber,
            _ => ErrorKind::Other,
        }
    }
}

/// For each of the file's boxes, the index into `seen` of its detection.
///
/// # Errors
/// [`MatchError::BadConfig`] for a tolerance that is not finite and positive,
/// [`MatchError::BadValue`] for a non-finite input or a size that is not positive,
/// [`MatchError::TooFewDetections`] and [`MatchError::TooManyDetections`] when the counts
/// differ, [`MatchError::Unplaceable`] for the first file box no detection fits,
/// [`MatchError::Crowded`] when boxes fit too few detections between them,
/// [`MatchError::Ambiguous`] when more than one assignment fits (see the module docs).
///
/// # Real-time
/// Allocates; meant for the first observation, not a control loop.
///
/// # Examples
/// ```
/// use slp_perception::lab_match::{FileBox, MatchConfig, SeenBox, match_boxes};
///
/// let file = [
///     FileBox { size_m: [0.10, 0.06, 0.05], start_m: None },
///     FileBox { size_m: [0.08, 0.08, 0.05], start_m: None },
/// ];
/// let seen = |x: f64, l: f64, w: f64| SeenBox::footprint([x, 0.0], l, w);
/// let dets = [seen(0.55, 0.081, 0.079), seen(0.38, 0.101, 0.060)];
/// let det_of = match_boxes(&dets, &file, &MatchConfig::default())?;
/// assert_eq!(det_of, [1, 0]);
/// // The labeller's rough positions: the matched detections' centres, in file order.
/// let labels: Vec<[f64; 2]> = det_of.iter().map(|&j| dets[j].centre_m).collect();
/// assert_eq!(labels, [[0.38, 0.0], [0.55, 0.0]]);
/// # Ok::<(), slp_perception::MatchError>(())
/// ```
pub fn match_boxes(
    seen: &[SeenBox],
    file: &[FileBox],
    cfg: &MatchConfig,
) -> Result<Vec<usize>, MatchError> {
    cfg.validate()?;
    check_inputs(seen, file)?;
    let fits: Vec<Vec<bool>> = file
        .iter()
        .map(|f| {
            seen.iter()
                .map(|s| refusals(s, f, cfg).is_empty())
                .collect()
        })
        .collect();
    if seen.len() != file.len() {
        return Err(count_mismatch(seen, file, &fits));
    }
    if let Some(index) = fits.iter().position(|row| !row.contains(&true)) {
        let (nearest, why) = nearest_of(seen.len(), |j| refusals(&seen[j], &file[index], cfg));
        return Err(MatchError::Unplaceable {
            index,
            file: file[index],
            nearest,
            nearest_box: Box::new(seen[nearest]),
            refusals: why,
        });
    }
    let owner = max_matching(&fits);
    let mut det_of = vec![usize::MAX; file.len()];
    for (j, o) in owner.iter().enumerate() {
        if let Some(i) = *o {
            det_of[i] = j;
        }
    }
    if let Some(u) = det_of.iter().position(|&j| j == usize::MAX) {
        return Err(crowded(u, seen, file, &fits, &owner, cfg));
    }
    if let Some(cycle) = shortest_swap(&fits, &det_of) {
        return Err(ambiguous(&cycle, seen, file, &det_of, cfg));
    }
    Ok(det_of)
}

fn check_inputs(seen: &[SeenBox], file: &[FileBox]) -> Result<(), MatchError> {
    let bad = |what, index, field, value, why| {
        Err(MatchError::BadValue {
            what,
            index,
            field,
            value,
            why,
        })
    };
    let check = |what, index, fields: &[(&'static str, f64, bool)]| {
        for &(field, value, size) in fields {
            if !value.is_finite() {
                return bad(what, index, field, value, "a finite number");
            }
            if size && value <= 0.0 {
                return bad(what, index, field, value, "a positive size");
            }
        }
        Ok(())
    };
    for (k, s) in seen.iter().enumerate() {
        check(
            "detection",
            k,
            &[
                ("x_m", s.centre_m[0], false),
                ("y_m", s.centre_m[1], false),
                ("length_m", s.length_m, true),
                ("width_m", s.width_m, true),
                ("height_m", s.height_m.unwrap_or(1.0), true),
            ],
        )?;
    }
    for (k, f) in file.iter().enumerate() {
        let [sx, sy] = f.start_m.unwrap_or([0.0; 2]);
        check(
            "file box",
            k,
            &[
                ("size[0]", f.size_m[0], true),
                ("size[1]", f.size_m[1], true),
                ("size[2]", f.size_m[2], true),
                ("start x", sx, false),
                ("start y", sy, false),
            ],
        )?;
    }
    Ok(())
}

fn count_mismatch(seen: &[SeenBox], file: &[FileBox], fits: &[Vec<bool>]) -> MatchError {
    if seen.len() < file.len() {
        MatchError::TooFewDetections {
            seen: seen.len(),
            expected: file.len(),
            unseen: (0..file.len())
                .filter(|&i| !fits[i].contains(&true))
                .map(|i| (i, file[i]))
                .collect(),
        }
    } else {
        MatchError::TooManyDetections {
            seen: seen.len(),
            expected: file.len(),
            extra: (0..seen.len())
                .filter(|&j| !fits.iter().any(|row| row[j]))
                .map(|j| (j, seen[j]))
                .collect(),
        }
    }
}

/// Of candidates `0..n`, the one nearest to fitting (the smallest worst ratio of a difference
/// to its tolerance; the first on a tie) and its refusals. `n` is not zero.
fn nearest_of(n: usize, refusals_of: impl Fn(usize) -> Vec<Refusal>) -> (usize, Vec<Refusal>) {
    let worst = |r: &[Refusal]| r.iter().map(Refusal::ratio).fold(0.0, f64::max);
    let mut best = (0, refusals_of(0));
    for k in 1..n {
        let r = refusals_of(k);
        if worst(&r) < worst(&best.1) {
            best = (k, r);
        }
    }
    best
}

/// A maximum matching of boxes (rows) to detections (columns) by augmenting paths, boxes in
/// file order: for each detection, the box that takes it.
fn max_matching(fits: &[Vec<bool>]) -> Vec<Option<usize>> {
    let m = fits.first().map_or(0, Vec::len);
    let mut owner = vec![None; m];
    for i in 0..fits.len() {
        let mut visited = vec![false; m];
        augment(i, fits, &mut visited, &mut owner);
    }
    owner
}

fn augment(
    i: usize,
    fits: &[Vec<bool>],
    visited: &mut [bool],
    owner: &mut [Option<usize>],
) -> bool {
    for j in 0..visited.len() {
        if fits[i][j] && !visited[j] {
            visited[j] = true;
            if owner[j].is_none_or(|k| augment(k, fits, visited, owner)) {
                owner[j] = Some(i);
                return true;
            }
        }
    }
    false
}

/// The boxes reachable from the unmatched box `u` by alternating paths fit only the detections
/// those paths reach, one fewer than them (else a path would augment the maximum matching).
fn crowded(
    u: usize,
    seen: &[SeenBox],
    file: &[FileBox],
    fits: &[Vec<bool>],
    owner: &[Option<usize>],
    cfg: &MatchConfig,
) -> MatchError {
    let mut boxes = vec![u];
    let mut detections = Vec::new();
    let mut k = 0;
    while k < boxes.len() {
        let i = boxes[k];
        k += 1;
        for (j, o) in owner.iter().enumerate() {
            if fits[i][j] && !detections.contains(&j) {
                detections.push(j);
                if let Some(next) = *o
                    && !boxes.contains(&next)
                {
                    boxes.push(next);
                }
            }
        }
    }
    boxes.sort_unstable();
    detections.sort_unstable();
    // The counts are equal and `u` is unmatched, so some detection is too.
    let left = owner.iter().position(Option::is_none).unwrap_or(0);
    let (n, why) = nearest_of(boxes.len(), |k| refusals(&seen[left], &file[boxes[k]], cfg));
    MatchError::Crowded {
        nearest: boxes[n],
        boxes,
        detections,
        left,
        left_box: Box::new(seen[left]),
        refusals: why,
    }
}

/// The shortest cycle of boxes each of which fits the next one's detection (the last the
/// first's): rotating them along it is a second feasible assignment. `None` when there is none,
/// i.e. the assignment is the only one.
fn shortest_swap(fits: &[Vec<bool>], det_of: &[usize]) -> Option<Vec<usize>> {
    let n = det_of.len();
    let mut best: Option<Vec<usize>> = None;
    for start in 0..n {
        // Breadth-first from `start` along "box a fits box b's detection", back to `start`.
        let mut parent = vec![usize::MAX; n];
        let mut queue = std::collections::VecDeque::from([start]);
        parent[start] = start;
        let mut end = None;
        'search: while let Some(a) = queue.pop_front() {
            for b in 0..n {
                if b == a || !fits[a][det_of[b]] {
                    continue;
                }
                if b == start {
                    end = Some(a);
                    break 'search;
                }
                if parent[b] == usize::MAX {
                    parent[b] = a;
                    queue.push_back(b);
                }
            }
        }
        let Some(mut a) = end else { continue };
        let mut cycle = vec![a];
        while a != start {
            a = parent[a];
            cycle.push(a);
        }
        cycle.reverse();
        if best.as_ref().is_none_or(|b| cycle.len() < b.len()) {
            best = Some(cycle);
        }
    }
    best
}

fn ambiguous(
    cycle: &[usize],
    seen: &[SeenBox],
    file: &[FileBox],
    det_of: &[usize],
    cfg: &MatchConfig,
) -> MatchError {
    let mut boxes = cycle.to_vec();
    boxes.sort_unstable();
    let mut detections: Vec<usize> = boxes.iter().map(|&i| det_of[i]).collect();
    detections.sort_unstable();
    let mut why = String::new();
    let sizes: Vec<String> = boxes.iter().map(|&i| file_size(&file[i])).collect();
    let any_split = detections.iter().any(|&j| seen[j].split);
    let tol = cfg.side_tolerance_m(file[boxes[0]].sides_m()[0], any_split);
    let (pronoun, either) = if boxes.len() == 2 {
        ("both", "either")
    } else {
        ("all", "any")
    };
    if sizes.iter().all(|s| *s == sizes[0]) {
        let _ = write!(
            why,
            "they are {pronoun} {}, within the size tolerance ({} mm) of {either} detection",
            sizes[0],
            mm(tol)
        );
    } else {
        let listed: Vec<String> = boxes
            .iter()
            .zip(&sizes)
            .map(|(i, s)| format!("{i} ({s})"))
            .collect();
        let _ = write!(
            why,
            "boxes {} fit each other's detections within the size tolerance ({} mm)",
            and_list(&listed),
            mm(tol)
        );
    }
    let heights: Vec<f64> = boxes.iter().map(|&i| file[i].size_m[2]).collect();
    let (lo, hi) = heights
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &v| {
            (l.min(v), h.max(v))
        });
    if hi - lo > cfg.height_tolerance_m {
        if !cfg.compare_heights {
            why.push_str(
                "; their heights differ, but heights are not compared (`compare_heights` is off)",
            );
        } else if detections.iter().any(|&j| seen[j].height_m.is_none()) {
            why.push_str("; their heights differ, but the camera did not measure them all");
        } else {
            let _ = write!(
                why,
                "; their heights differ, but by less than the height tolerance ({} mm) from \
                 the heights measured",
                mm(cfg.height_tolerance_m)
            );
        }
    }
    let with_start: Vec<usize> = boxes
        .iter()
        .copied()
        .filter(|&i| file[i].start_m.is_some())
        .collect();
    let without: Vec<String> = boxes
        .iter()
        .filter(|&&i| file[i].start_m.is_none())
        .map(usize::to_string)
        .collect();
    let start_tol = mm(cfg.start_tolerance_m);
    if with_start.is_empty() {
        let none = if boxes.len() == 2 {
            "neither"
        } else {
            "none of them"
        };
        let _ = write!(
            why,
            ", and the file gives {none} a start; give a start for one of them"
        );
    } else {
        let owners: Vec<String> = with_start.iter().map(usize::to_string).collect();
        let (whose, is) = if owners.len() == 1 {
            (format!("box {}'s start", owners[0]), "is")
        } else {
            (format!("the starts of boxes {}", and_list(&owners)), "are")
        };
        let _ = write!(
            why,
            ", and {whose} {is} within the start tolerance ({start_tol} mm) of the detections \
             they trade; "
        );
        if without.is_empty() {
            why.push_str("give starts nearer the boxes, or place the boxes farther apart");
        } else {
            let _ = write!(
                why,
                "give a start for {} {}",
                if without.len() == 1 { "box" } else { "boxes" },
                and_list(&without)
            );
        }
    }
    MatchError::Ambiguous {
        boxes,
        detections,
        why,
    }
}

/// Metres as millimetres, to 0.1 mm, without a trailing `.0`.
fn mm(v_m: f64) -> String {
    let tenths = (v_m * 1e4).round();
    if tenths == 0.0 {
        "0".to_owned()
    } else if tenths % 10.0 == 0.0 {
        format!("{:.0}", tenths / 10.0)
    } else {
        format!("{:.1}", tenths / 10.0)
    }
}

fn file_size(f: &FileBox) -> String {
    let [l, w] = f.sides_m();
    format!("{} x {} x {} mm", mm(l), mm(w), mm(f.size_m[2]))
}

fn seen_size(s: &SeenBox) -> String {
    let [l, w] = s.sides_m();
    let h = s
        .height_m
        .map_or(String::new(), |h| format!(" x {}", mm(h)));
    let split = if s.split { ", split" } else { "" };
    format!(
        "{} x {}{h} mm at ({}, {}) mm{split}",
        mm(l),
        mm(w),
        mm(s.centre_m[0]),
        mm(s.centre_m[1])
    )
}

/// `1 box`, `2 boxes`.
fn boxes(n: usize) -> String {
    format!("{n} {}", if n == 1 { "box" } else { "boxes" })
}

/// `a`, `a and b`, `a, b and c`.
fn and_list(items: &[String]) -> String {
    match items {
        [] => String::new(),
        [a] => a.clone(),
        [init @ .., last] => format!("{} and {last}", init.join(", ")),
    }
}

fn list(one: &str, many: &str, indices: &[usize]) -> String {
    let items: Vec<String> = indices.iter().map(usize::to_string).collect();
    let noun = if items.len() == 1 { one } else { many };
    format!("{noun} {}", and_list(&items))
}

fn join_refusals(r: &[Refusal]) -> String {
    let items: Vec<String> = r.iter().map(ToString::to_string).collect();
    and_list(&items)
}

fn describe_unseen(unseen: &[(usize, FileBox)]) -> String {
    if unseen.is_empty() {
        return "every file box fits some detection, so which is missing cannot be told \
                (hidden, out of view, or touching boxes seen as one?)"
            .to_owned();
    }
    let items: Vec<String> = unseen
        .iter()
        .map(|(i, f)| format!("box {i} ({})", file_size(f)))
        .collect();
    format!("no detection fits {}", and_list(&items))
}

fn describe_extra(extra: &[(usize, SeenBox)]) -> String {
    if extra.is_empty() {
        return "every detection fits some file box, so which is extra cannot be told \
                (is something on the table that the file does not list?)"
            .to_owned();
    }
    let items: Vec<String> = extra
        .iter()
        .map(|(j, s)| format!("detection {j} ({})", seen_size(s)))
        .collect();
    format!("no file box fits {}", and_list(&items))
}

fn describe_left(nearest: usize, r: &[Refusal]) -> String {
    format!(
        "the nearest of those boxes, box {nearest}, refuses it: {}",
        join_refusals(r)
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn seen(x: f64, y: f64, l: f64, w: f64) -> SeenBox {
        SeenBox::footprint([x, y], l, w)
    }

    fn file(size_m: [f64; 3], start_m: Option<[f64; 2]>) -> FileBox {
        FileBox { size_m, start_m }
    }

    #[test]
    fn millimetres_are_printed_to_a_tenth_without_a_trailing_zero() {
        assert_eq!(mm(0.08), "80");
        assert_eq!(mm(0.0832), "83.2");
        assert_eq!(mm(-0.00001), "0");
        assert_eq!(mm(-0.08), "-80");
        assert_eq!(mm(0.0064), "6.4");
    }

    #[test]
    fn the_side_tolerance_is_the_absolute_part_plus_the_relative_one() {
        let cfg = MatchConfig::default();
        assert!((cfg.side_tolerance_m(0.08, false) - 0.0064).abs() < 1e-12);
        assert!((cfg.side_tolerance_m(0.08, true) - 0.0104).abs() < 1e-12);
    }

    #[test]
    fn every_failed_criterion_is_named() {
        let cfg = MatchConfig {
            compare_heights: true,
            ..MatchConfig::default()
        };
        let mut s = seen(0.5, 0.0, 0.10, 0.04);
        s.height_m = Some(0.08);
        let r = refusals(&s, &file([0.06, 0.08, 0.05], Some([0.3, 0.0])), &cfg);
        let text: Vec<String> = r.iter().map(ToString::to_string).collect();
        assert_eq!(
            text,
            [
                "its length is 100 mm against the file's 80 mm (tolerance 6.4 mm)",
                "its width is 40 mm against the file's 60 mm (tolerance 5.8 mm)",
                "its height is 80 mm against the file's 50 mm (tolerance 15 mm)",
                "its centre is 200 mm from the file's start (tolerance 100 mm)",
            ]
        );
    }

    #[test]
    fn a_side_just_inside_its_tolerance_fits_and_just_outside_does_not() {
        let cfg = MatchConfig::default();
        let f = file([0.08, 0.06, 0.05], None);
        assert!(refusals(&seen(0.0, 0.0, 0.0863, 0.06), &f, &cfg).is_empty());
        assert_eq!(refusals(&seen(0.0, 0.0, 0.0865, 0.06), &f, &cfg).len(), 1);
        // A split detection gets the looser absolute part.
        let mut split = seen(0.0, 0.0, 0.0865, 0.06);
        split.split = true;
        assert!(refusals(&split, &f, &cfg).is_empty());
    }

    #[test]
    fn the_shortest_swap_is_named_when_a_longer_one_exists_too() {
        // Boxes 0, 1, 2 can rotate (0 -> 1 -> 2 -> 0) and boxes 1 and 2 can also swap.
        let fits = vec![
            vec![true, true, false],
            vec![false, true, true],
            vec![true, true, true],
        ];
        let cycle = shortest_swap(&fits, &[0, 1, 2]);
        let mut c = cycle.unwrap_or_default();
        c.sort_unstable();
        assert_eq!(c, [1, 2]);
        // Only a rotation of all three.
        let fits = vec![
            vec![true, true, false],
            vec![false, true, true],
            vec![true, false, true],
        ];
        assert_eq!(shortest_swap(&fits, &[0, 1, 2]), Some(vec![0, 1, 2]));
        // A triangular pattern has a single assignment.
        let fits = vec![
            vec![true, false, false],
            vec![true, true, false],
            vec![true, true, true],
        ];
        assert_eq!(shortest_swap(&fits, &[0, 1, 2]), None);
    }

    #[test]
    fn bad_tolerances_are_refused_by_name() {
        for cfg in [
            MatchConfig {
                size_tolerance_m: 0.0,
                ..MatchConfig::default()
            },
            MatchConfig {
                start_tolerance_m: f64::NAN,
                ..MatchConfig::default()
            },
            MatchConfig {
                size_tolerance_rel: -0.1,
                ..MatchConfig::default()
            },
        ] {
            let e = match_boxes(&[], &[], &cfg);
            assert!(matches!(e, Err(MatchError::BadConfig { .. })), "{e:?}");
        }
        let rel0 = MatchConfig {
            size_tolerance_rel: 0.0,
            ..MatchConfig::default()
        };
        assert_eq!(match_boxes(&[], &[], &rel0), Ok(vec![]));
    }
}
