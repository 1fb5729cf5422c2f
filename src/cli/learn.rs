//! `slp learn`: the arm pushes one box K times in the simulator with the full stack (control,
//! perception and this learning loop as nodes over iceoryx2; the camera calibrated with the arm
//! first), with varied edges and offsets, and prints per push the learned parameters, their
//! uncertainty and the error of the model learned so far on that push (predicted before it,
//! measured after it by the camera). `--report DIR` writes `learning.png`, `learn.json` and
//! `pushes.jsonl` (the pushes as a push log). `--from FILE.jsonl` fits a push log instead
//! (`learn_from`).

use std::path::PathBuf;
use std::process::ExitCode;

use serde::Serialize;
use slp_hal::PlanarPose;
use slp_planner::executor::{World, disambiguate_axes};
use slp_planner::geometry::{Footprint, inside_table, overlap, path_overlaps};
use slp_planner::rrt::pusher_path;
use slp_planner::{
    BoxSize, CoulombPatch, Edge, EstimatorKind, LearnedFriction, LearnedViscous, MotionModel,
    Noise, Observation, PlanStep, PlannerError, Prediction, Push, PushRecord, PusherMotion, Reach,
    Table, learn_step,
};
use slp_sim::scenario::Scenario;

use crate::cli::{EXIT_BAD_INPUT, EXIT_FAULT};
use crate::runtime::ipc::{Names, Shutdown};
use crate::runtime::nodes::NodeError;
use crate::runtime::nodes::mission::{Prepared, prepare};
use crate::runtime::pushes;
use crate::runtime::reach::IkReach;
use crate::runtime::run::{RunOptions, Site, run_stack};
use slp_planner::push_log::LoggedPush;

/// Pusher speed of a learning push, m/s.
const SPEED_M_S: f64 = 0.02;
/// Pusher travel of a learning push, m.
const TRAVEL_M: f64 = 0.05;
/// Offsets tried, as fractions of the half edge, in turn.
const OFFSETS: [f64; 6] = [0.35, -0.25, 0.15, -0.45, 0.0, 0.3];
/// Points of the pusher path.
const PATH_SAMPLES: usize = 24;
/// Room kept to the table's edge and to other boxes, m.
const MARGIN_M: f64 = 0.01;

/// Which estimator.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum EstimatorArg {
    /// The paper's law, eqs. (9)-(11).
    Paper,
    /// The iterated EKF on log-parameters over all pushes.
    Rls,
    /// The 3-state EKF with the centre of friction's shift, learning along the pusher's
    /// commanded track with pusher-box friction (experimental, see docs/planner-notes.md).
    RlsShift,
    /// The 3-state EKF with the effective pusher-box friction, learning along the pusher's
    /// commanded track (experimental, see docs/planner-notes.md).
    RlsFriction,
    /// A limit surface with the pusher-box friction, the centre of friction's shift under the
    /// push's tipping moment and (where the evidence selects it) its static offset, all learned
    /// from the box's own pushes by a batch fit, predicting and learning along the pusher's
    /// path (`slp_planner::LearnedFriction`, docs/planner-notes.md).
    Friction,
}

impl From<EstimatorArg> for EstimatorKind {
    fn from(a: EstimatorArg) -> Self {
        match a {
            EstimatorArg::Paper => Self::Paper,
            EstimatorArg::Rls => Self::Rls,
            EstimatorArg::RlsShift => Self::RlsShift,
            EstimatorArg::RlsFriction => Self::RlsPusherFriction,
            EstimatorArg::Friction => Self::Friction,
        }
    }
}

impl EstimatorArg {
    /// The estimator as the mission's motion model, or why it cannot be one.
    ///
    /// # Errors
    /// An estimator the executor cannot plan with.
    pub fn for_mission(self) -> Result<EstimatorKind, String> {
        Ok(self.into())
    }
}

/// The model being learned.
enum Learner {
    Viscous(LearnedViscous, EstimatorKind),
    Friction(Box<LearnedFriction>),
}

impl MotionModel for Learner {
    fn predict(&self, push: &Push) -> Result<Prediction, PlannerError> {
        match self {
            Self::Viscous(m, _) => m.predict(push),
            Self::Friction(m) => m.predict(push),
        }
    }

    fn update(&mut self, push: &Push, observed: &Observation) -> Result<(), PlannerError> {
        match self {
            Self::Viscous(m, _) => m.update(push, observed),
            Self::Friction(m) => m.update(push, observed),
        }
    }
}

/// Arguments of `slp learn`.
#[derive(clap::Args, Debug, Clone)]
pub struct LearnArgs {
    /// A scenario file, or the name of a built-in scenario.
    #[arg(long, default_value = "three-boxes")]
    pub scenario: String,
    /// The box to push (its id: scenario order).
    #[arg(long = "box", default_value_t = 0)]
    pub box_id: usize,
    /// Pushes.
    #[arg(long, default_value_t = 6, value_parser = clap::value_parser!(u32).range(1..=60))]
    pub pushes: u32,
    /// The estimator. The default is the one that predicted best on the surveys, both MuJoCo's
    /// push logs and the simulator's (README, "Learning"); the mission's default is `rls`.
    #[arg(long, value_enum, default_value_t = EstimatorArg::Friction)]
    pub estimator: EstimatorArg,
    /// Print one JSON object on stdout and nothing else.
    #[arg(long)]
    pub json: bool,
    /// Write learning.png, pushes.png, learn.json and pushes.jsonl to this directory (with
    /// --from: learn.json and pushes.png).
    #[arg(long, value_name = "DIR")]
    pub report: Option<PathBuf>,
    /// Override the scenario's seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// The stack's configuration file (as `slp run --config`): the controller, IK, loop,
    /// force estimate, and the mass guess of `[executor]`.
    #[arg(long, value_name = "FILE", value_parser = crate::cli::parse_config, conflicts_with = "from")]
    pub config: Option<Box<crate::runtime::config::StackConfig>>,
    /// Fit the estimator to this push log (JSON Lines, `../shared/docs/push-log.md`) instead
    /// of pushing in the simulator: per push the prediction, its error and what was learned.
    #[arg(long, value_name = "FILE.jsonl", conflicts_with_all = ["scenario", "box_id", "pushes", "seed"])]
    pub from: Option<PathBuf>,
}

/// Simulator truth of the pushed box.
#[derive(Debug, Clone, Serialize)]
pub struct LearnTruth {
    /// Coulomb friction box-table.
    pub friction: f64,
    /// Mass, kg.
    pub mass_kg: f64,
    /// `c` of the Coulomb model of the simulator's support grid at the mean offset of the
    /// pushes (what the learned `c` should approach), m.
    pub coulomb_equivalent_c_m: Option<f64>,
}

/// The JSON of `slp learn`.
#[derive(Debug, Clone, Serialize)]
pub struct LearnReport {
    /// Scenario name.
    pub scenario: String,
    /// The pushed box.
    #[serde(rename = "box")]
    pub box_id: usize,
    /// The estimator's name (`EstimatorKind::name`).
    pub estimator: &'static str,
    /// One record per push, in order; push k's prediction used pushes 1..k-1 only.
    pub pushes: Vec<PushRecord>,
    /// The executed pushes (edge, offset, start pose, duration).
    pub executed: Vec<Push>,
    /// Held-out calibration error, m.
    pub calibration_error_m: f64,
    /// Simulated time, s.
    pub sim_time_s: f64,
    /// Wall time, s.
    pub wall_time_s: f64,
    /// Simulator only.
    pub truth: LearnTruth,
    /// Why the run stopped early, if it did.
    pub stopped_early: Option<String>,
    /// Pushes whose outcome the estimator refused (its estimate unchanged by them).
    pub not_learned: Vec<NotLearned>,
    /// The pushes as a push log records them (`pushes.jsonl` beside `learn.json`).
    #[serde(skip)]
    pub push_log: Vec<LoggedPush>,
}

/// The learning loop's result.
struct Learned {
    push_log: Vec<LoggedPush>,
    records: Vec<PushRecord>,
    executed: Vec<Push>,
    residual: f64,
    stopped_early: Option<String>,
    not_learned: Vec<NotLearned>,
}

/// A push the estimator did not learn from.
#[derive(Debug, Clone, Serialize)]
pub struct NotLearned {
    /// The push (from 1).
    pub push: usize,
    /// Why.
    pub why: String,
}

/// The pusher's commanded track of a push, as the push compiler commands it
/// ([`pushes::commanded_track`]).
fn commanded_track(
    path: &[[f64; 2]],
    duration_s: f64,
    speed_m_s: f64,
    radius_m: f64,
) -> Result<slp_planner::PusherTrack, slp_planner::PlannerError> {
    let planned = pushes::PlannedPush {
        path_m: path,
        duration_s,
        speed_m_s,
    };
    let points_m =
        pushes::commanded_track(&planned).map_err(|_| slp_planner::PlannerError::NotFinite {
            what: "pusher path",
        })?;
    Ok(slp_planner::PusherTrack {
        points_m,
        dt_s: pushes::TRACK_DT_S,
        mu_pusher: crate::cli::learn_from::PUSHER_FRICTION_PRIOR,
        radius_m,
    })
}

/// Push `push`'s record: the estimator's `c` and its uncertainty (the friction model's is its
/// limit surface's).
fn record(push: usize, report: &slp_planner::StepReport, model: &Learner) -> PushRecord {
    match model {
        Learner::Viscous(m, _) => PushRecord::new(push, report, &m.estimate()),
        Learner::Friction(m) => PushRecord::new(push, report, &m.estimate()),
    }
}

/// The candidate pushes of push `k`, in the order they are tried.
fn candidates(k: usize, start: PlanarPose, size: BoxSize, radius_m: f64) -> Vec<Push> {
    let mut out = Vec::new();
    for j in 0..Edge::ALL.len() * OFFSETS.len() {
        let edge = Edge::ALL[(k + j) % Edge::ALL.len()];
        let frac = OFFSETS[(k + j / Edge::ALL.len()) % OFFSETS.len()];
        let (_, half) = edge.half_extents(size);
        out.push(Push {
            start,
            size,
            edge,
            offset_m: frac * half,
            motion: PusherMotion::BodyNormal {
                speed_m_s: SPEED_M_S,
            },
            duration_s: TRAVEL_M / SPEED_M_S,
            pusher_radius_m: radius_m,
        });
    }
    out
}

/// The first candidate the arm can execute that keeps the box on the table and clear of the
/// others, with its predicted pusher path.
/// What a learning push must respect besides the box itself.
struct Room<'a, R> {
    config: &'a [PlanarPose],
    sizes: &'a [BoxSize],
    table: Table,
    reach: &'a R,
    radius_m: f64,
}

fn choose<M: MotionModel, R: Reach>(
    k: usize,
    model: &M,
    id: usize,
    room: &Room<'_, R>,
) -> Option<(Push, Vec<[f64; 2]>)> {
    let Room {
        config,
        sizes,
        table,
        reach,
        radius_m,
    } = *room;
    let table = &table;
    let others: Vec<Footprint> = config
        .iter()
        .zip(sizes)
        .enumerate()
        .filter(|(i, _)| *i != id)
        .map(|(_, (p, s))| Footprint::new(*p, *s))
        .collect();
    for push in candidates(k, config[id], sizes[id], radius_m) {
        let Ok(pred) = model.predict(&push) else {
            continue;
        };
        let end = Footprint::new(pred.outcome.pose, sizes[id]);
        if !inside_table(&end, table, MARGIN_M) || others.iter().any(|o| overlap(&end, o, MARGIN_M))
        {
            continue;
        }
        let Ok(path) = pusher_path(model, &push, radius_m, PATH_SAMPLES) else {
            continue;
        };
        if others
            .iter()
            .any(|o| path_overlaps(&path, radius_m + MARGIN_M, o))
        {
            continue;
        }
        if reach.reachable(&path) {
            return Some((push, path));
        }
    }
    None
}

fn learn_loop(
    scenario: &Scenario,
    names: &Names,
    shutdown: &Shutdown,
    args: &LearnArgs,
    timeout: std::time::Duration,
) -> Result<Learned, NodeError> {
    let config = args.config.as_deref().cloned().unwrap_or_default();
    let mass_guess_kg = config.executor.mass_guess_kg;
    let node = crate::runtime::ipc::create_node(names, "planner")?;
    let Prepared {
        mut world,
        residual,
        ..
    } = prepare(&node, &scenario.lab(), names, shutdown, timeout, &config)?;
    let plan_err = |e: &dyn std::fmt::Display| NodeError::Plan {
        message: e.to_string(),
    };
    let surveyed = world.survey().map_err(|e| plan_err(&e))?;
    let sizes: Vec<BoxSize> = surveyed
        .iter()
        .map(|(_, s)| BoxSize::new(s[0], s[1]))
        .collect();
    let id = args.box_id;
    let size = sizes[id];
    let (push_z, safe_z) = world.heights_m();
    // Mass unknown to the robot: a nominal guess (the kinematics do not depend on it).
    let mut model = match EstimatorKind::from(args.estimator) {
        EstimatorKind::Friction => Learner::Friction(Box::new(
            LearnedFriction::for_box(size, mass_guess_kg, Noise::default())
                .map_err(|e| plan_err(&e))?,
        )),
        kind => Learner::Viscous(
            LearnedViscous::for_box(kind, size.length_m, size.width_m, mass_guess_kg)
                .map_err(|e| plan_err(&e))?,
            kind,
        ),
    };
    let reach = IkReach::configured(world.model(), &config, args.seed.unwrap_or(scenario.seed))
        .with_heights(push_z, safe_z);
    let table = Table {
        center_m: scenario.table.center,
        size_m: scenario.table.size,
    };
    let radius = scenario.pusher.radius_m;
    let mut config: Vec<PlanarPose> = surveyed.iter().map(|(p, _)| *p).collect();
    let mut records = Vec::new();
    let mut executed = Vec::new();
    let mut stopped_early = None;
    let mut not_learned = Vec::new();
    for k in 0..args.pushes as usize {
        let room = Room {
            config: &config,
            sizes: &sizes,
            table,
            reach: &reach,
            radius_m: radius,
        };
        let Some((push, path)) = choose(k, &model, id, &room) else {
            stopped_early = Some(format!(
                "no push of box {id} keeps it on the table and within the arm's reach after {k} pushes"
            ));
            break;
        };
        let step = PlanStep {
            box_id: id,
            push,
            pusher_path_m: path,
            config: config.clone(),
        };
        let feedback = match world.push(&step) {
            Ok(f) => f,
            Err(e) => {
                stopped_early = Some(e.to_string());
                break;
            }
        };
        let seen = world.observe().map_err(|e| plan_err(&e))?;
        let Some(Some(pose)) = seen.get(id).copied() else {
            stopped_early = Some(format!("perception lost box {id}"));
            break;
        };
        // Read the heading in the axes the robot expects (the camera cannot tell a rectangle
        // from itself turned by pi, nor a near-square box's sides apart).
        let track = commanded_track(&step.pusher_path_m, push.duration_s, SPEED_M_S, radius);
        let predicted = match (&model, &track) {
            // The friction model predicts what the arm's path does to the box (the pusher's
            // friction included).
            (Learner::Friction(m), Ok(t)) => m.predict_along(&push, t),
            _ => model.predict(&push),
        }
        .map_err(|e| plan_err(&e))?;
        let pose = disambiguate_axes(vec![pose], &[predicted.outcome.pose], &[size])[0];
        world.reread_last_end(id, pose);
        let observed = Observation {
            pose,
            mean_force_n: feedback.mean_force_n,
        };
        let (report, refused) = learn_push(&mut model, &push, track, predicted, &observed);
        if let Some(why) = refused {
            not_learned.push(NotLearned { push: k + 1, why });
        }
        let rec = record(k + 1, &report, &model);
        if !args.json {
            crate::runtime::logs::node_log!("learn", "{}", progress_line(k + 1, &push, &rec));
        }
        records.push(rec);
        executed.push(push);
        for (slot, s) in config.iter_mut().zip(&seen) {
            if let Some(p) = s {
                *slot = *p;
            }
        }
    }
    if let Err(e) = world.finish() {
        crate::runtime::logs::node_log!("planner", "final park: {e}");
    }
    Ok(Learned {
        push_log: world.push_log().to_vec(),
        records,
        executed,
        residual,
        stopped_early,
        not_learned,
    })
}

/// The report of a push the model predicted as `predicted` and the camera saw at `pose`.
fn step_report(predicted: Prediction, pose: PlanarPose) -> slp_planner::StepReport {
    let p = predicted.outcome.pose;
    slp_planner::StepReport {
        prediction: predicted,
        prediction_error_m: (p.x_m - pose.x_m).hypot(p.y_m - pose.y_m),
        prediction_error_rad: slp_planner::angle_error(
            p.theta_rad,
            pose.theta_rad,
            std::f64::consts::TAU,
        ),
    }
}

/// Learns from the observed outcome of `push` (along the commanded `track` for the estimators
/// that learn along it): the push's report, and why the estimator refused the outcome when it
/// did (the model is then unchanged and the report is the prediction's error).
fn learn_push(
    model: &mut Learner,
    push: &Push,
    track: Result<slp_planner::PusherTrack, PlannerError>,
    predicted: Prediction,
    observed: &Observation,
) -> (slp_planner::StepReport, Option<String>) {
    let along_track = match model {
        Learner::Viscous(_, kind) => matches!(
            kind,
            EstimatorKind::RlsShift | EstimatorKind::RlsPusherFriction
        ),
        Learner::Friction(_) => true,
    };
    let pose = observed.pose;
    let stepped = if along_track {
        track.and_then(|track| {
            match model {
                Learner::Viscous(m, _) => m.update_along(push, &track, observed)?,
                Learner::Friction(m) => m.update_along(push, &track, observed)?,
            }
            Ok(step_report(predicted, pose))
        })
    } else {
        learn_step(model, push, observed)
    };
    match stepped {
        Ok(r) => (r, None),
        Err(e) => (step_report(predicted, pose), Some(e.to_string())),
    }
}

/// The progress line of push `push_no`.
fn progress_line(push_no: usize, push: &Push, rec: &PushRecord) -> String {
    format!(
        "slp learn: push {:>2} edge {:?} offset {:+5.1} mm: c {:5.1} mm{}, alpha1 {}{}, prediction error {:4.1} mm {:4.1} deg",
        push_no,
        push.edge,
        push.offset_m * 1e3,
        rec.c_m * 1e3,
        rec.c_std_m
            .map_or(String::new(), |s| format!(" +- {:.1}", s * 1e3)),
        rec.alpha1.map_or("-".into(), |a| format!("{a:.1} N s/m")),
        rec.mu.map_or(String::new(), |mu| format!(
            ", mu {mu:.3} (log std {:.3})",
            rec.mu_log_std.unwrap_or(f64::NAN)
        )),
        rec.prediction_error_m * 1e3,
        rec.prediction_error_rad.to_degrees()
    )
}

/// The simulator's Coulomb patch of box `b` (its support layout, loads at rest, friction and
/// weight) in the axes of a camera that measured its footprint as `seen`: the layout turned by
/// a quarter when the camera's length is the box's breadth. Truth, for the report only.
fn true_patch(b: &slp_sim::scenario::BoxSpec, seen: BoxSize) -> Result<CoulombPatch, PlannerError> {
    let grid = slp_sim::SimConfig::default().support_grid;
    let body = b.support.points_body(b.size_m[0], b.size_m[1], grid);
    let turned = (seen.length_m - b.size_m[1]).abs() < (seen.length_m - b.size_m[0]).abs();
    let points: Vec<[f64; 2]> = body
        .iter()
        .map(|p| if turned { [p[1], -p[0]] } else { *p })
        .collect();
    let shares = slp_sim::support::rest_shares(&points).unwrap_or_else(|| vec![1.0; points.len()]);
    let supports: Vec<slp_planner::SupportPoint> = points
        .iter()
        .zip(&shares)
        .map(|(p, w)| slp_planner::SupportPoint {
            x_m: p[0],
            y_m: p[1],
            weight: w.max(0.0),
        })
        .collect();
    CoulombPatch::from_points(
        &supports,
        b.friction,
        b.mass_kg * slp_planner::model::G_M_S2,
    )
}

/// Runs `slp learn`.
///
/// # Errors
/// A message for bad input (`Err(Ok(message))`) or a node failure (`Err(Err(error))`).
pub fn learn(args: &LearnArgs) -> Result<LearnReport, Result<String, NodeError>> {
    let scenario = Scenario::resolve(&args.scenario).map_err(|e| Ok(e.to_string()))?;
    if args.box_id >= scenario.boxes.len() {
        return Err(Ok(format!(
            "--box {}: scenario {} has boxes 0 to {}",
            args.box_id,
            scenario.name,
            scenario.boxes.len() - 1
        )));
    }
    let opts = RunOptions {
        rig: crate::runtime::rig::RigOptions {
            seed: args.seed,
            config: args.config.as_deref().cloned().unwrap_or_default(),
            ..crate::runtime::rig::RigOptions::default()
        },
        ..RunOptions::default()
    };
    let a = args.clone();
    let timeout = opts.peer_timeout;
    let s = scenario.clone();
    let (control, learned, wall_time_s) =
        run_stack(Site::World(&scenario), &opts, move |names, stop| {
            learn_loop(&s, names, stop, &a, timeout)
        })
        .map_err(Err)?;
    let b = &scenario.boxes[args.box_id];
    // The true box in the true body axes: the executed pushes are in the camera's axes, which
    // may be a quarter turn off; the mean over the pushes' (edge, offset) of the Coulomb c is
    // the same for a box and its quarter-turned self only when taken in matching axes, so the
    // true support layout is turned into the camera's axes (the first push's size).
    let coulomb_equivalent_c_m = learned.executed.first().and_then(|first| {
        let patch = true_patch(b, first.size).ok()?;
        let cs: Vec<f64> = learned
            .executed
            .iter()
            .filter_map(|p| patch.equivalent_c_at(p.size, p.edge, p.offset_m).ok())
            .collect();
        (!cs.is_empty()).then(|| cs.iter().sum::<f64>() / cs.len() as f64)
    });
    Ok(LearnReport {
        scenario: scenario.name.clone(),
        box_id: args.box_id,
        estimator: EstimatorKind::from(args.estimator).name(),
        pushes: learned.records,
        executed: learned.executed,
        calibration_error_m: learned.residual,
        sim_time_s: control.track.sim_time_s,
        wall_time_s,
        truth: LearnTruth {
            friction: b.friction,
            mass_kg: b.mass_kg,
            coulomb_equivalent_c_m,
        },
        stopped_early: learned.stopped_early,
        not_learned: learned.not_learned,
        push_log: learned.push_log,
    })
}

/// `slp learn` as the CLI runs it.
#[must_use]
pub fn run(args: &LearnArgs) -> ExitCode {
    if let Some(path) = &args.from {
        let draw = |dir: &std::path::Path, pushes: &[LoggedPush], fitted: &[_]| {
            crate::cli::pushes_png::write_pushes_png(&dir.join("pushes.png"), pushes, fitted)
                .map_err(|e| e.to_string())
        };
        return crate::cli::learn_from::run(
            args.estimator.into(),
            path,
            args.json,
            args.report.as_deref(),
            &draw,
        );
    }
    crate::runtime::nodes::set_quiet(args.json);
    if let Some(dir) = &args.report
        && let Err(e) = std::fs::create_dir_all(dir)
    {
        eprintln!(
            "slp: cannot create the report directory {}: {e}",
            dir.display()
        );
        return ExitCode::from(EXIT_BAD_INPUT);
    }
    let report = match learn(args) {
        Ok(r) => r,
        Err(Ok(bad)) => {
            eprintln!("slp: {bad}");
            return ExitCode::from(EXIT_BAD_INPUT);
        }
        Err(Err(e)) => {
            eprintln!("slp: {e}");
            return ExitCode::from(EXIT_FAULT);
        }
    };
    if let Some(dir) = &args.report {
        let learning = crate::cli::report_png::LearningInput {
            boxes: vec![crate::cli::report_png::BoxLearning {
                id: report.box_id,
                points: report
                    .pushes
                    .iter()
                    .map(crate::cli::report_png::LearningPoint::from)
                    .collect(),
            }],
        };
        let png = dir.join("learning.png");
        if let Err(e) = crate::cli::report_png::write_learning_png(&png, &learning) {
            eprintln!("slp: writing {}: {e}", png.display());
            return ExitCode::from(EXIT_FAULT);
        }
        let json = dir.join("learn.json");
        let text = serde_json::to_string_pretty(&report).unwrap_or_default();
        if let Err(e) = std::fs::write(&json, text) {
            eprintln!("slp: writing {}: {e}", json.display());
            return ExitCode::from(EXIT_FAULT);
        }
        let log = dir.join("pushes.jsonl");
        let written = slp_planner::push_log::to_jsonl(&report.push_log)
            .map_err(|e| e.to_string())
            .and_then(|text| std::fs::write(&log, text).map_err(|e| e.to_string()));
        if let Err(e) = written {
            eprintln!("slp: writing {}: {e}", log.display());
            return ExitCode::from(EXIT_FAULT);
        }
        // The same pushes refitted as a log, drawn push by push.
        let drawn = crate::cli::learn_from::fit(args.estimator.into(), &report.push_log).and_then(
            |(fitted, _)| {
                crate::cli::pushes_png::write_pushes_png(
                    &dir.join("pushes.png"),
                    &report.push_log,
                    &fitted,
                )
                .map_err(|e| e.to_string())
            },
        );
        if let Err(e) = drawn {
            eprintln!("slp: writing {}: {e}", dir.join("pushes.png").display());
            return ExitCode::from(EXIT_FAULT);
        }
    }
    if args.json {
        if let Err(code) = crate::cli::print_json(&report) {
            return code;
        }
    } else {
        if let Some(c) = report.truth.coulomb_equivalent_c_m {
            println!(
                "box {} of {}: true friction {:.2}, Coulomb-equivalent c {:.1} mm",
                report.box_id,
                report.scenario,
                report.truth.friction,
                c * 1e3
            );
        }
        if let Some(why) = &report.stopped_early {
            println!("stopped early: {why}");
        }
    }
    if report.stopped_early.is_some() {
        return ExitCode::from(1);
    }
    ExitCode::SUCCESS
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::ValueEnum as _;

    #[test]
    fn every_estimator_flag_names_the_planners_estimator_of_that_name() {
        let flags: Vec<(String, &'static str)> = EstimatorArg::value_variants()
            .iter()
            .map(|a| {
                let flag = a
                    .to_possible_value()
                    .map(|v| v.get_name().to_owned())
                    .unwrap_or_default();
                (flag, EstimatorKind::from(*a).name())
            })
            .collect();
        for (flag, name) in &flags {
            assert_eq!(flag, name);
        }
        let names: Vec<&str> = EstimatorKind::ALL.iter().map(|k| k.name()).collect();
        let listed: Vec<&str> = flags.iter().map(|(_, n)| *n).collect();
        assert_eq!(names, listed);
    }
}
