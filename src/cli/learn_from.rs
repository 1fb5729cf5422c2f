//! `slp learn --from FILE.jsonl`: the learner fitted to a push log (`slp_planner::push_log`), push
//! by push as the mission learns online. Per push, in file order: the end pose predicted from
//! the start, the pusher's path and what was learned from that box's earlier pushes; its error;
//! the parameters learned after it. The summary gives the errors from each box's third push on.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::ExitCode;

use serde::Serialize;
use slp_hal::PlanarPose;
use slp_planner::{
    BoxSize, EstimatorKind, LearnedFriction, LearnedViscous, LoggedPushPlan, Noise, Observation,
    PlannerError, Prediction, angle_error, logged_push,
};

use crate::cli::EXIT_BAD_INPUT;
use crate::cli::bench::hist::percentile;
use slp_planner::push_log::{self, LogPose, LoggedPush};

/// Pusher-box friction assumed by the estimators that do not learn it: a prior, not a
/// measurement (a steel or plastic ball on cardboard or wood is about 0.2-0.3).
pub const PUSHER_FRICTION_PRIOR: f64 = 0.25;
/// A nominal mass, kg, for the estimators' force prior: a log carries no mass, and the motion
/// does not depend on it.
const MASS_GUESS_KG: f64 = 0.4;
/// Push force below which the pusher counts as not touching, N.
const CONTACT_FORCE_N: f64 = 0.1;
/// The summary counts a box's pushes from this one on (from 1): the first two teach the model.
pub const SCORED_FROM_PUSH: usize = 3;

/// What a learner reports of itself after a push.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Learned {
    /// The viscous `c` the model is (equivalent to), m.
    pub c_m: f64,
    /// Its standard deviation, m, where the estimator has one.
    pub c_std_m: Option<f64>,
    /// Further parameters by name (SI units in the name), with their standard deviations as
    /// `<name>_std` where known.
    #[serde(flatten)]
    pub more: BTreeMap<&'static str, f64>,
}

/// A learner that can be fitted to logged pushes.
pub trait LogLearner {
    /// The end pose of `plan` predicted from what was learned so far.
    ///
    /// # Errors
    /// The model's errors.
    fn predict(&self, plan: &LoggedPushPlan) -> Result<Prediction, PlannerError>;

    /// Learns from `plan`'s observed outcome; on error the model is unchanged.
    ///
    /// # Errors
    /// The model's errors (a refused outcome among them).
    fn learn(&mut self, plan: &LoggedPushPlan, observed: &Observation) -> Result<(), PlannerError>;

    /// The parameters learned so far.
    fn learned(&self) -> Learned;
}

impl LogLearner for LearnedFriction {
    fn predict(&self, plan: &LoggedPushPlan) -> Result<Prediction, PlannerError> {
        self.predict_along(&plan.push, &plan.track)
    }

    fn learn(&mut self, plan: &LoggedPushPlan, observed: &Observation) -> Result<(), PlannerError> {
        self.update_along(&plan.push, &plan.track, observed)
    }

    fn learned(&self) -> Learned {
        let mut more = BTreeMap::new();
        let Ok(p) = self.parameters() else {
            return Learned {
                c_m: f64::NAN,
                c_std_m: None,
                more,
            };
        };
        for (name, std_name, (v, s)) in [
            ("mu_pusher", "mu_pusher_std", p.mu_pusher),
            ("shift_m", "shift_m_std", p.shift_m),
            ("shape_p", "shape_p_std", p.shape_p),
            ("anisotropy", "anisotropy_std", p.anisotropy),
        ] {
            more.insert(name, v);
            more.insert(std_name, s);
        }
        if let Some((o, s)) = p.offset_m {
            more.insert("offset_x_m", o[0]);
            more.insert("offset_y_m", o[1]);
            more.insert("offset_x_m_std", s[0]);
            more.insert("offset_y_m_std", s[1]);
        }
        more.insert("offset_log_bayes", p.offset_log_bayes);
        Learned {
            c_m: p.c_m.0,
            c_std_m: Some(p.c_m.1),
            more,
        }
    }
}

impl LogLearner for LearnedViscous {
    fn predict(&self, plan: &LoggedPushPlan) -> Result<Prediction, PlannerError> {
        self.predict_along(&plan.push, &plan.track)
    }

    fn learn(&mut self, plan: &LoggedPushPlan, observed: &Observation) -> Result<(), PlannerError> {
        self.update_along(&plan.push, &plan.track, observed)
    }

    fn learned(&self) -> Learned {
        let e = self.estimate();
        let mut more = BTreeMap::new();
        if let Some(a) = e.alpha1 {
            more.insert("alpha1_n_s_m", a);
        }
        if let Some(a) = e.alpha2 {
            more.insert("alpha2_n_m_s_rad", a);
        }
        if let Some((s, _)) = self.shift_m() {
            more.insert("shift_m", s);
        }
        if let Some(mu) = self.pusher_friction() {
            more.insert("mu_pusher", mu);
        }
        Learned {
            c_m: e.c_m,
            c_std_m: e.c_std_m,
            more,
        }
    }
}

/// The learner of one box, new at its first push.
///
/// # Errors
/// An estimator that cannot learn from a log (it needs what a log does not give), or a
/// degenerate size.
fn learner_for(kind: EstimatorKind, size: BoxSize) -> Result<Box<dyn LogLearner>, String> {
    match kind {
        EstimatorKind::Friction => LearnedFriction::for_box(size, MASS_GUESS_KG, Noise::default())
            .map(|m| Box::new(m) as Box<dyn LogLearner>)
            .map_err(|e| e.to_string()),
        kind => LearnedViscous::for_box(kind, size.length_m, size.width_m, MASS_GUESS_KG)
            .map(|m| Box::new(m) as Box<dyn LogLearner>)
            .map_err(|e| e.to_string()),
    }
}

/// One push of the log, fitted.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FittedPush {
    /// The log's line (from 1).
    pub line: usize,
    /// The box's id.
    #[serde(rename = "box")]
    pub box_id: u64,
    /// This box's push number, from 1.
    pub push: usize,
    /// Whether the pusher's path touches the box at all (a miss is predicted as no motion).
    pub touched: bool,
    /// The pose predicted from the box's earlier pushes (the prior for its first).
    pub predicted: LogPose,
    /// The logged `end`, its heading unwrapped to within a half turn of the prediction's.
    pub observed: LogPose,
    /// Position error of the prediction, m.
    pub error_m: f64,
    /// Heading error of the prediction, rad.
    pub error_rad: f64,
    /// The mean logged push force while touching, N; absent without a force.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mean_force_n: Option<f64>,
    /// The parameters learned after this push.
    pub learned: Learned,
    /// Why the learner refused this push's outcome (it learned nothing from it).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub not_learned: Option<String>,
}

/// Median and 90th percentile of the errors of the scored pushes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ErrorSummary {
    /// Pushes scored.
    pub pushes: usize,
    /// m.
    pub median_m: f64,
    /// m.
    pub p90_m: f64,
    /// m.
    pub max_m: f64,
    /// rad.
    pub median_rad: f64,
    /// rad.
    pub p90_rad: f64,
    /// rad.
    pub max_rad: f64,
}

impl ErrorSummary {
    fn of(pushes: &[&FittedPush]) -> Self {
        let sorted = |f: fn(&FittedPush) -> f64| {
            let mut v: Vec<f64> = pushes.iter().map(|p| f(p)).collect();
            v.sort_by(f64::total_cmp);
            v
        };
        let m = sorted(|p| p.error_m);
        let r = sorted(|p| p.error_rad);
        Self {
            pushes: pushes.len(),
            median_m: percentile(&m, 0.5),
            p90_m: percentile(&m, 0.9),
            max_m: percentile(&m, 1.0),
            median_rad: percentile(&r, 0.5),
            p90_rad: percentile(&r, 0.9),
            max_rad: percentile(&r, 1.0),
        }
    }
}

/// The JSON of `slp learn --from`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LogReport {
    /// The log.
    pub from: String,
    /// The estimator's name.
    pub estimator: &'static str,
    /// Boxes in the log.
    pub boxes: usize,
    /// Every push, in file order.
    pub pushes: Vec<FittedPush>,
    /// From each box's [`SCORED_FROM_PUSH`]th push on.
    pub scored: ErrorSummary,
}

/// The mean force magnitude over the samples that touch, N.
fn mean_force(force: Option<&Vec<[f64; 3]>>) -> Option<f64> {
    let touching: Vec<f64> = force?
        .iter()
        .map(|f| f[1].hypot(f[2]))
        .filter(|m| *m > CONTACT_FORCE_N)
        .collect();
    (!touching.is_empty()).then(|| touching.iter().sum::<f64>() / touching.len() as f64)
}

/// `end` with its heading within a half turn of `near`'s (a log may wrap headings to
/// (-pi, pi]; the learner compares headings unwrapped).
fn unwrapped(end: PlanarPose, near: f64) -> PlanarPose {
    let d = slp_hal::math::wrap_angle(end.theta_rad - near);
    PlanarPose::new(end.x_m, end.y_m, near + d)
}

/// Fits `kind` to `pushes`, push by push.
///
/// # Errors
/// A message naming the line for a push the planner cannot take (a degenerate box or path) or
/// an estimator that cannot learn from a log.
pub fn fit(kind: EstimatorKind, pushes: &[LoggedPush]) -> Result<(Vec<FittedPush>, usize), String> {
    let mut learners: BTreeMap<u64, (Box<dyn LogLearner>, usize)> = BTreeMap::new();
    let mut out = Vec::with_capacity(pushes.len());
    for (i, p) in pushes.iter().enumerate() {
        let line = i + 1;
        let size = BoxSize::new(p.size.length_m, p.size.breadth_m);
        let at = |e: &dyn std::fmt::Display| format!("push {line} (box {}): {e}", p.box_id);
        let (model, count) = match learners.entry(p.box_id) {
            std::collections::btree_map::Entry::Occupied(e) => e.into_mut(),
            std::collections::btree_map::Entry::Vacant(e) => {
                e.insert((learner_for(kind, size)?, 0))
            }
        };
        *count += 1;
        let start = PlanarPose::from(p.start);
        let plan = logged_push(
            start,
            size,
            p.pusher.radius_m,
            &p.pusher.path,
            PUSHER_FRICTION_PRIOR,
        )
        .map_err(|e| at(&e))?;
        let predicted = match &plan {
            Some(plan) => model.predict(plan).map_err(|e| at(&e))?.outcome.pose,
            None => start,
        };
        let observed = unwrapped(PlanarPose::from(p.end), predicted.theta_rad);
        let mean_force_n = mean_force(p.force.as_ref());
        let not_learned = plan.as_ref().and_then(|plan| {
            let obs = Observation {
                pose: observed,
                mean_force_n,
            };
            model.learn(plan, &obs).err().map(|e| e.to_string())
        });
        out.push(FittedPush {
            line,
            box_id: p.box_id,
            push: *count,
            touched: plan.is_some(),
            predicted: predicted.into(),
            observed: observed.into(),
            error_m: (predicted.x_m - observed.x_m).hypot(predicted.y_m - observed.y_m),
            error_rad: angle_error(
                predicted.theta_rad,
                observed.theta_rad,
                std::f64::consts::TAU,
            ),
            mean_force_n,
            learned: model.learned(),
            not_learned,
        });
    }
    Ok((out, learners.len()))
}

/// The report of fitting `kind` to the log at `path`, and the log's pushes.
///
/// # Errors
/// The log's read or format error, or [`fit`]'s.
pub fn report(kind: EstimatorKind, path: &Path) -> Result<(LogReport, Vec<LoggedPush>), String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let pushes = push_log::parse(&text).map_err(|e| format!("{}: {e}", path.display()))?;
    let (fitted, boxes) = fit(kind, &pushes)?;
    let scored: Vec<&FittedPush> = fitted
        .iter()
        .filter(|p| p.push >= SCORED_FROM_PUSH)
        .collect();
    let scored = ErrorSummary::of(&scored);
    Ok((
        LogReport {
            from: path.display().to_string(),
            estimator: kind.name(),
            boxes,
            pushes: fitted,
            scored,
        },
        pushes,
    ))
}

/// One line per push for the terminal.
fn push_line(p: &FittedPush) -> String {
    let more: Vec<String> = p
        .learned
        .more
        .iter()
        .map(|(k, v)| format!("{k} {v:.4}"))
        .collect();
    format!(
        "line {:>3} box {:>2} push {:>2}{}: predicted ({:.4}, {:.4}, {:+.3}) observed ({:.4}, {:.4}, {:+.3}), error {:5.1} mm {:5.1} deg; c {:.1} mm{}{}{}",
        p.line,
        p.box_id,
        p.push,
        if p.touched { "" } else { " (missed)" },
        p.predicted.x_m,
        p.predicted.y_m,
        p.predicted.theta_rad,
        p.observed.x_m,
        p.observed.y_m,
        p.observed.theta_rad,
        p.error_m * 1e3,
        p.error_rad.to_degrees(),
        p.learned.c_m * 1e3,
        p.learned
            .c_std_m
            .map_or(String::new(), |s| format!(" +- {:.1}", s * 1e3)),
        if more.is_empty() {
            String::new()
        } else {
            format!(", {}", more.join(", "))
        },
        p.not_learned
            .as_ref()
            .map_or(String::new(), |w| format!(" [not learned: {w}]"))
    )
}

/// Draws the pictures of a fitted log into a report directory: `(dir, the log, its fit)`.
pub type DrawFit<'a> = &'a dyn Fn(&Path, &[LoggedPush], &[FittedPush]) -> Result<(), String>;

/// Writes `learn.json` of `report` (fitted to `pushes`) into `dir`, and what `draw` draws.
fn write_report(
    dir: &Path,
    report: &LogReport,
    pushes: &[LoggedPush],
    draw: DrawFit<'_>,
) -> Result<(), String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let json = dir.join("learn.json");
    let text = serde_json::to_string_pretty(report).map_err(|e| e.to_string())?;
    std::fs::write(&json, text).map_err(|e| format!("{}: {e}", json.display()))?;
    draw(dir, pushes, &report.pushes)
}

/// `slp learn --from` as the CLI runs it; `report_dir` gets `learn.json` and what `draw` draws
/// (the CLI's `pushes.png`).
#[must_use]
pub fn run(
    kind: EstimatorKind,
    path: &Path,
    json: bool,
    report_dir: Option<&Path>,
    draw: DrawFit<'_>,
) -> ExitCode {
    let (report, pushes) = match report(kind, path) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("slp: {e}");
            return ExitCode::from(EXIT_BAD_INPUT);
        }
    };
    if let Some(dir) = report_dir
        && let Err(e) = write_report(dir, &report, &pushes, draw)
    {
        eprintln!("slp: writing the report: {e}");
        return ExitCode::from(crate::cli::EXIT_FAULT);
    }
    if json {
        return match crate::cli::print_json(&report) {
            Ok(()) => ExitCode::SUCCESS,
            Err(code) => code,
        };
    }
    for p in &report.pushes {
        println!("{}", push_line(p));
    }
    let s = &report.scored;
    println!(
        "{} on {} boxes, {} pushes from each box's push {SCORED_FROM_PUSH} on: error median {:.1} mm {:.1} deg, 90th percentile {:.1} mm {:.1} deg, max {:.1} mm {:.1} deg",
        report.estimator,
        report.boxes,
        s.pushes,
        s.median_m * 1e3,
        s.median_rad.to_degrees(),
        s.p90_m * 1e3,
        s.p90_rad.to_degrees(),
        s.max_m * 1e3,
        s.max_rad.to_degrees()
    );
    if s.pushes == 0 {
        tracing::warn!(target: "slp::learn", "no box has {SCORED_FROM_PUSH} pushes: nothing is scored");
    }
    ExitCode::SUCCESS
}
