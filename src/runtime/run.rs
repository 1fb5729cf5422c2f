//! The mission's stack (paper section IV) on a scenario, its nodes as threads of this process
//! linked by iceoryx2: control over the simulator (lockstep, frozen while the arm rests),
//! perception over the simulated camera, and the mission planner; and the report of
//! `scenario-format.md` built from what they did. The CLI prints it and draws its pictures.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serde::Serialize;
use slp_hal::PlanarPose;
use slp_planner::executor::StopReason;
use slp_planner::{BoxSize, pose_error};
use slp_sim::scenario::{LabScenario, Scenario};

use crate::runtime::ipc::{Names, Shutdown};
use crate::runtime::lab_camera::CameraSpec;
use crate::runtime::nodes::mission::{MissionOptions, MissionOutcome, run_mission};
use crate::runtime::nodes::{ControlReport, NodeError, NodeOptions, run_backend_control};
use crate::runtime::rig::RigOptions;

/// One box in the report (`scenario-format.md`).
#[derive(Debug, Clone, Serialize)]
pub struct RunBox {
    /// Box id (scenario order).
    pub id: usize,
    /// Final centre error, as the camera saw it, m.
    pub final_error_m: f64,
    /// Final orientation error modulo the footprint's symmetry, rad.
    pub final_error_rad: f64,
    /// Pushes of this box.
    pub pushes: u32,
    /// Learned translational damping (with a force estimate only), N s/m.
    pub alpha1: Option<f64>,
    /// Learned rotational damping (with a force estimate only), N m s.
    pub alpha2: Option<f64>,
    /// Learned `c = sqrt(alpha2 / alpha1)`, m.
    pub c: f64,
    /// Its one-sigma uncertainty, m.
    pub c_std: Option<f64>,
    /// The learned model's error on the box's last push, m.
    pub prediction_error_m: Option<f64>,
}

/// Simulator-only truth of one box.
#[derive(Debug, Clone, Serialize)]
pub struct TruthBox {
    /// Box id.
    pub id: usize,
    /// True Coulomb friction.
    pub friction: f64,
    /// True mass, kg.
    pub mass_kg: f64,
    /// True final pose.
    pub final_pose: PlanarPose,
    /// True final centre error, m.
    pub final_error_m: f64,
    /// True final orientation error, rad.
    pub final_error_rad: f64,
    /// True final tilt: the box's vertical axis against the world's, rad (0 standing, about
    /// `pi / 2` fallen on a side; a box tilted more than a few degrees is one the camera's
    /// top-face fit may no longer find).
    pub final_tilt_rad: f64,
}

/// The scenario's boxes at their true final `poses` (tilts `tilts_rad`, 0 where not given):
/// each with its goal errors, and whether every box is within the goal tolerance.
#[must_use]
pub fn truth_boxes(
    scenario: &Scenario,
    poses: &[PlanarPose],
    tilts_rad: Option<&[f64]>,
) -> (Vec<TruthBox>, bool) {
    let boxes: Vec<TruthBox> = scenario
        .boxes
        .iter()
        .zip(poses)
        .enumerate()
        .map(|(id, (b, p))| {
            let (e, a) = pose_error(p, &b.goal, BoxSize::new(b.size_m[0], b.size_m[1]));
            TruthBox {
                id,
                friction: b.friction,
                mass_kg: b.mass_kg,
                final_pose: *p,
                final_error_m: e,
                final_error_rad: a,
                final_tilt_rad: tilts_rad.and_then(|t| t.get(id).copied()).unwrap_or(0.0),
            }
        })
        .collect();
    let success = boxes.len() == scenario.boxes.len()
        && boxes.iter().all(|b| {
            b.final_error_m <= scenario.goal_tolerance.position_m
                && b.final_error_rad <= scenario.goal_tolerance.angle_rad
        });
    (boxes, success)
}

/// A hinge of the scenario, with what the camera made of it.
#[derive(Debug, Clone, Serialize)]
pub struct TruthHinge {
    /// The two boxes, as in the scenario file.
    pub boxes: [usize; 2],
    /// The anchor in world x, y at the true final poses (the mean of the point as carried by
    /// each box), m.
    pub anchor: [f64; 2],
    /// Distance from the detected anchor (`hinges_detected`, at the final observation) to
    /// `anchor`, m; `None` when the hinge was not detected.
    pub detected_anchor_error_m: Option<f64>,
    /// The push after which the detector (fed the same observations as during the run) first
    /// reported the hinge; `None` when it never did.
    pub detected_after_push: Option<u32>,
    /// How many pushes up to `detected_after_push` moved either box of the pair (by more than
    /// 2 mm or 1 degree between the observations before and after).
    pub pair_pushes_to_detect: Option<u32>,
}

/// Simulator-only fields.
#[derive(Debug, Clone, Serialize)]
pub struct Truth {
    /// Per box.
    pub boxes: Vec<TruthBox>,
    /// The scenario's hinges.
    pub hinges: Vec<TruthHinge>,
    /// Whether every box is truly within the tolerance.
    pub success: bool,
}

/// The version of the run report's format ([`RunReport::format_version`], and `report.json`'s
/// top level): raised when a key changes meaning or goes away, not when one is added.
pub const REPORT_FORMAT_VERSION: u32 = 1;

/// The JSON object `slp run --json` prints.
#[derive(Debug, Clone, Serialize)]
pub struct RunReport {
    /// [`REPORT_FORMAT_VERSION`].
    pub format_version: u32,
    /// Scenario name.
    pub scenario: String,
    /// The lab file's name when the stack knew the table from one (`slp run --lab`), not from
    /// the scenario.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lab: Option<String>,
    /// The motion model the boxes were planned and learned with (`--estimator`).
    pub estimator: &'static str,
    /// Every box within the goal tolerance (as observed).
    pub success: bool,
    /// Why the run ended.
    pub stop: StopReason,
    /// Pushes executed.
    pub pushes: u32,
    /// Replans.
    pub replans: u32,
    /// Simulated time, s.
    pub sim_time_s: f64,
    /// Wall time, s.
    pub wall_time_s: f64,
    /// Per box.
    pub boxes: Vec<RunBox>,
    /// Hinges found between boxes from their observed motion (paper III-C: the relative
    /// centre of rotation, decided by a rigid / revolute / free model comparison), in the
    /// final configuration. The planner plans with each as it is reported during the run.
    pub hinges_detected: Vec<slp_perception::hinge::DetectedHinge>,
    /// What each pushed hinged pair's own filter learned (its members' `c` and the ratio of
    /// their friction loads); the per-box figures in `boxes` are the boxes' lone pushes only.
    pub pairs_learned: Vec<slp_planner::PairLearned>,
    /// Held-out calibration error, m.
    pub calibration_error_m: Option<f64>,
    /// Control loop figures.
    pub control: ControlFigures,
    /// Simulator only.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub truth: Option<Truth>,
    /// Where `--report` wrote its files.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub report_dir: Option<PathBuf>,
    /// When the run ended on "no plan": the planning problem it ended on, whole (`slp bench
    /// plan --case` plans it again).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub failed_planning: Option<FailedPlanning>,
    /// The stack's configuration the run had (the defaults, or as `--config FILE` set it).
    pub config: crate::runtime::config::StackConfig,
}

/// A planning problem a run ended on, and the reach it was planned with.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct FailedPlanning {
    /// The reach.
    pub reach: crate::runtime::nodes::mission::ReachSpec,
    /// The problem and everything else the planner was given.
    pub case: slp_planner::PlanningCase,
}

/// The control loop's side of the run.
#[derive(Debug, Clone, Serialize)]
pub struct ControlFigures {
    /// Largest tracking error while a trajectory ran, m.
    pub max_tracking_error_m: f64,
    /// The trajectory that had it (its sequence number, as in the control node's log).
    pub max_tracking_error_seq: Option<u64>,
    /// Lowest pusher centre, m.
    pub min_pusher_height_m: f64,
    /// Trajectories accepted, refused, done.
    pub trajectories_accepted: u64,
    /// Refused by the check.
    pub trajectories_refused: u64,
    /// Done.
    pub trajectories_done: u64,
    /// A fault that stopped the loop.
    pub fault: Option<String>,
    /// Control deadlines missed (real-time pacing; 0 in lockstep).
    pub overruns: u64,
    /// With `--fault`: the injected faults that took effect in the control node.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub faults_taken: Option<crate::runtime::nodes::FaultsTaken>,
}

/// `slp run` settings.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Pacing, seed, backend.
    pub rig: RigOptions,
    /// Progress lines on stderr.
    pub progress: bool,
    /// Write the report and pictures here.
    pub report_dir: Option<PathBuf>,
    /// Stops the run (besides SIGINT / SIGTERM).
    pub shutdown: Shutdown,
    /// How long a node waits for a peer.
    pub peer_timeout: Duration,
    /// Record every message of the run to this MCAP file (`slp run --record`).
    pub record: Option<crate::runtime::record::RecordSpec>,
    /// Faults to inject (`slp run --fault`, see [`crate::runtime::faults`]).
    pub faults: Vec<crate::runtime::faults::FaultSpec>,
    /// The motion model the mission plans and learns with.
    pub estimator: slp_planner::EstimatorKind,
    /// What the mission and perception know of the table (`slp run --lab FILE`); `None`: the
    /// scenario's lab view ([`Scenario::lab`]), the starts known. With a lab file, perception
    /// labels the boxes by matching them to the file's at its first look.
    pub lab: Option<LabScenario>,
    /// The camera the perception node reads on an arm (`slp run --camera DEV|sim-lab`): a V4L2
    /// capture device or the frames of `slp sim serve`; `None`: the simulated camera.
    pub camera: Option<CameraSpec>,
}

impl Default for RunOptions {
    fn default() -> Self {
        Self {
            rig: RigOptions::default(),
            progress: false,
            report_dir: None,
            shutdown: Shutdown::new(),
            peer_timeout: crate::runtime::nodes::DEFAULT_PEER_TIMEOUT,
            record: None,
            faults: Vec::new(),
            estimator: slp_planner::EstimatorKind::Rls,
            lab: None,
            camera: None,
        }
    }
}

/// Runs the mission: control, perception and planner nodes as threads, under a private
/// instance `run-<pid>-<k>`.
///
/// # Errors
/// [`NodeError`] when a node cannot start, a peer never appears or the calibration fails.
pub fn run(site: Site<'_>, opts: &RunOptions) -> Result<(RunReport, MissionOutcome), NodeError> {
    let seed = opts.rig.seed.unwrap_or(site.seed());
    let mopts = MissionOptions {
        peer_timeout: opts.peer_timeout,
        exec: opts.rig.config.exec_config(seed, opts.estimator),
        config: opts.rig.config.clone(),
        progress: opts.progress,
        faults: opts.faults.clone(),
    };
    let lab = match (&opts.lab, site) {
        (Some(lab), _) => lab.clone(),
        (None, Site::World(s)) => s.lab(),
        (None, Site::Lab(l)) => l.clone(),
    };
    let (control, outcome, wall_time_s) = run_stack(site, opts, move |names, stop| {
        run_mission(&lab, names, stop, &mopts)
    })?;
    let mut report = build_report(
        site,
        &control,
        &outcome,
        wall_time_s,
        opts.report_dir.as_deref(),
    );
    report.lab = match site {
        Site::World(_) => opts.lab.as_ref().map(|l| l.name.clone()),
        Site::Lab(l) => Some(l.name.clone()),
    };
    Ok((report, outcome))
}

/// Where the perception node's frames come from.
enum Frames {
    /// The simulated camera over the scenes of the world (labels from the scenario, or from
    /// the lab file where one is given).
    Scene(Scenario, Option<LabScenario>),
    /// A lab's camera (a V4L2 capture device, or the frames of `slp sim serve`), the table
    /// known from the lab file.
    Lab(CameraSpec, LabScenario),
}

impl Frames {
    /// The frames of `site` with `opts` (its camera device, its lab file).
    fn of(site: Site<'_>, opts: &RunOptions) -> Result<Self, NodeError> {
        let lab = opts.lab.clone();
        match (site, &opts.camera) {
            (Site::World(s), Some(camera)) => {
                Ok(Self::Lab(camera.clone(), lab.unwrap_or_else(|| s.lab())))
            }
            (Site::Lab(l), Some(camera)) => Ok(Self::Lab(camera.clone(), l.clone())),
            (Site::World(s), None) => Ok(Self::Scene(s.clone(), lab)),
            (Site::Lab(_), None) => Err(NodeError::Setup {
                message: "a real arm's mission needs a camera (--camera DEV|sim-lab)".into(),
            }),
        }
    }

    /// The perception node over these frames until `stop`, `seeing` them so (the camera faults
    /// among `faults`, seeded by `seed`, on the simulated camera).
    fn run(
        self,
        names: &Names,
        stop: &Shutdown,
        seeing: crate::runtime::nodes::perception::Seeing,
        faults: &[crate::runtime::faults::FaultSpec],
        seed: u64,
    ) -> Result<crate::runtime::nodes::perception::PerceptionOutcome, NodeError> {
        use crate::runtime::nodes::perception::{
            run_device_perception, run_lab_camera_perception, run_sim_perception_with_faults,
        };
        match self {
            Self::Scene(s, lab) => {
                run_sim_perception_with_faults(names, stop, &s, lab.as_ref(), seeing, faults, seed)
            }
            Self::Lab(CameraSpec::Device(device), lab) => {
                run_device_perception(names, stop, &device, &lab, seeing)
            }
            Self::Lab(CameraSpec::SimLab { instance }, lab) => {
                run_lab_camera_perception(names, stop, &instance, &lab, seeing)
            }
        }
    }
}

/// The recorder of `opts.record`, subscribed to every service of `names`; `None` without one.
fn start_recorder(
    site: Site<'_>,
    opts: &RunOptions,
    names: &Names,
    seed: u64,
) -> Result<Option<crate::runtime::record::Recorder>, NodeError> {
    let (spec, scenario) = match (&opts.record, site) {
        (None, _) => return Ok(None),
        (Some(spec), Site::World(scenario)) => (spec, scenario),
        (Some(_), Site::Lab(_)) => {
            return Err(NodeError::Setup {
                message: "a run on a real arm is not recorded (a recording replays a scenario)"
                    .into(),
            });
        }
    };
    let meta = crate::runtime::record::run_meta(
        names,
        scenario,
        spec,
        seed,
        opts.peer_timeout,
        &opts.faults,
        &opts.rig.config,
    );
    crate::runtime::record::start(names, spec, meta)
        .map(Some)
        .map_err(|e| NodeError::Setup {
            message: e.to_string(),
        })
}

/// Where a stack runs: a simulated world, or a lab's table.
#[derive(Debug, Clone, Copy)]
pub enum Site<'a> {
    /// A simulated world (the simulator, or the LWA3 driver on the simulated lab): its scenario.
    World(&'a Scenario),
    /// A real arm and camera (the LWA3 on a CAN interface, a V4L2 camera): the lab file, and
    /// no truth.
    Lab(&'a LabScenario),
}

impl Site<'_> {
    /// The scenario's or the lab file's name.
    #[must_use]
    pub fn name(&self) -> &str {
        match self {
            Self::World(s) => &s.name,
            Self::Lab(l) => &l.name,
        }
    }

    fn seed(&self) -> u64 {
        match self {
            Self::World(s) => s.seed,
            Self::Lab(l) => l.seed,
        }
    }
}

/// Runs the control node (over a simulated world: lockstep, frozen while the arm rests; over a
/// real arm: real time) and the perception node (over the simulated camera, or the V4L2 camera
/// of [`RunOptions::camera`]) as threads, under a private instance `run-<pid>-<k>`, and
/// `planner` on a third thread against them; stops the stack when the planner returns.
///
/// # Errors
/// [`NodeError`] from the control node, or the planner's; a lab without a camera, or a recording
/// of one, is a setup error.
pub fn run_stack<T: Send + 'static>(
    site: Site<'_>,
    opts: &RunOptions,
    planner: impl FnOnce(&Names, &Shutdown) -> Result<T, NodeError> + Send + 'static,
) -> Result<(ControlReport, T, f64), NodeError> {
    static RUNS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let _ = crate::runtime::ipc::shutdown::install_signal_handlers();
    let k = RUNS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let instance = format!("run-{}-{k}", std::process::id());
    let names = Names::new(&instance)?;
    let stack = Shutdown::new();
    let node_opts = NodeOptions {
        rig: opts.rig.clone(),
        instance: instance.clone(),
        peer_timeout: opts.peer_timeout,
        shutdown: stack.clone(),
        freeze_when_settled: true,
        faults: opts.faults.clone(),
        ..NodeOptions::default()
    };
    let seed = opts.rig.seed.unwrap_or(site.seed());
    // A CPU hog, when asked for, loads the machine for the whole run.
    let _hog = crate::runtime::faults::CpuHog::for_faults(&opts.faults);
    let frames = Frames::of(site, opts)?;
    // The recorder subscribes to every service before a node starts, so it misses nothing.
    let recorder = start_recorder(site, opts, &names, seed)?;
    let wall = Instant::now();
    let spawn = |name: &str| std::thread::Builder::new().name(name.to_owned());
    let thread_err = |e: std::io::Error| NodeError::Thread {
        message: e.to_string(),
    };
    let perception = {
        let names = names.clone();
        let stop = stack.clone();
        let seeing =
            crate::runtime::nodes::perception::Seeing::of(&opts.rig.config, opts.peer_timeout);
        let faults = opts.faults.clone();
        spawn("slp-perception")
            .spawn(move || {
                let r = frames.run(&names, &stop, seeing, &faults, seed);
                // A perception node that cannot run (a camera that does not open) leaves the
                // planner waiting for it: stop the stack now.
                if r.is_err() {
                    stop.request();
                }
                r
            })
            .map_err(thread_err)?
    };
    let planner_done = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let planned = {
        let names = names.clone();
        let stop = stack.clone();
        let done = planner_done.clone();
        spawn("slp-planner")
            .spawn(move || {
                let r = planner(&names, &stop);
                // A failed planner leaves the control loop holding: stop the stack now.
                if r.is_err() {
                    stop.request();
                }
                done.store(true, std::sync::atomic::Ordering::Release);
                r
            })
            .map_err(thread_err)?
    };
    // Forward the caller's stop into the stack's; and stop a control node that has not ended
    // a peer timeout after the planner finished (its last trajectory asks it to stop).
    let forward = {
        let outer = opts.shutdown.clone();
        let inner = stack.clone();
        let done = planner_done.clone();
        let grace = opts.peer_timeout;
        spawn("slp-stop")
            .spawn(move || {
                let mut done_at: Option<Instant> = None;
                while !inner.is_requested() {
                    if outer.is_requested() {
                        inner.request();
                    }
                    if done.load(std::sync::atomic::Ordering::Acquire) {
                        let t = *done_at.get_or_insert_with(Instant::now);
                        if t.elapsed() > grace {
                            inner.request();
                        }
                    }
                    std::thread::sleep(Duration::from_millis(10));
                }
            })
            .map_err(thread_err)?
    };
    let control = match site {
        Site::World(scenario) => run_backend_control(scenario, &node_opts),
        Site::Lab(lab) => crate::runtime::nodes::run_arm_control(lab, &node_opts),
    };
    if control.is_err() {
        stack.request();
    }
    let planned = planned.join();
    stack.request();
    let perceived = perception.join();
    let _ = forward.join();
    if let Some(r) = recorder {
        let summary = r.finish().map_err(|e| NodeError::Setup {
            message: e.to_string(),
        })?;
        crate::runtime::logs::node_log!(
            "run",
            "{}",
            crate::runtime::record::summary_line(&summary)
        );
    }
    let (control, _summary) = control?;
    // The perception node's failure is the cause of the planner's, which only saw it stop.
    if let Ok(Err(e)) = perceived {
        return Err(e);
    }
    let outcome = planned.map_err(|_| NodeError::Thread {
        message: "the planner thread panicked".into(),
    })??;
    Ok((control, outcome, wall.elapsed().as_secs_f64()))
}

/// A hinge detector set up as the mission's (its settings, the footprints perception measured),
/// fed nothing yet.
fn mission_detector(outcome: &MissionOutcome) -> slp_perception::hinge::HingeDetector {
    let n = outcome.exec.first_observation.len();
    let mut det = slp_perception::hinge::HingeDetector::new(n, outcome.config.hinge_config());
    for (i, s) in outcome.measured_sizes_m.iter().enumerate().take(n) {
        det.set_box_size(i, [s[0], s[1]]);
    }
    det
}

/// The hinges the camera's observations of a mission show: every observed configuration (the
/// first, then the one after each push) through the hinge detector, with the footprints
/// perception measured.
#[must_use]
pub fn detect_hinges(outcome: &MissionOutcome) -> Vec<slp_perception::hinge::DetectedHinge> {
    let exec = &outcome.exec;
    let mut det = mission_detector(outcome);
    let frames =
        std::iter::once(&exec.first_observation).chain(exec.history.iter().map(|h| &h.after));
    for (k, cfg) in frames.enumerate() {
        let poses: Vec<Option<PlanarPose>> = cfg.iter().copied().map(Some).collect();
        let _ = det.update(k as u64 + 1, &poses);
    }
    det.hinges()
}

/// The detector's timeline for the pair `[a, b]`: fed the first observation, then the one after
/// each push, as during the run: the push after which it first reported the pair, and how many
/// pushes up to then moved either box (more than 2 mm or 1 degree).
#[must_use]
pub fn hinge_timeline(outcome: &MissionOutcome, [a, b]: [usize; 2]) -> Option<(u32, u32)> {
    use slp_perception::hinge::HingeDetector;
    let exec = &outcome.exec;
    let mut det = mission_detector(outcome);
    let pair = [a.min(b), a.max(b)];
    let feed = |det: &mut HingeDetector, k: u64, c: &[PlanarPose]| {
        let poses: Vec<Option<PlanarPose>> = c.iter().copied().map(Some).collect();
        let _ = det.update(k, &poses);
        det.hinges().iter().any(|h| h.boxes == pair)
    };
    if feed(&mut det, 1, &exec.first_observation) {
        return Some((0, 0));
    }
    let moved = |p: &PlanarPose, q: &PlanarPose| {
        (p.x_m - q.x_m).hypot(p.y_m - q.y_m) > 0.002
            || (p.theta_rad - q.theta_rad).abs() > 1f64.to_radians()
    };
    let mut pair_pushes = 0u32;
    for (k, h) in exec.history.iter().enumerate() {
        if [a, b]
            .iter()
            .any(|&i| match (h.before.get(i), h.after.get(i)) {
                (Some(p), Some(q)) => moved(p, q),
                _ => false,
            })
        {
            pair_pushes += 1;
        }
        if feed(&mut det, k as u64 + 2, &h.after) {
            return Some((h.index, pair_pushes));
        }
    }
    None
}

fn truth_hinge(
    scenario: &Scenario,
    h: &slp_sim::scenario::HingeSpec,
    final_poses: &[PlanarPose],
    detected: &[slp_perception::hinge::DetectedHinge],
    outcome: &MissionOutcome,
) -> TruthHinge {
    let [a, b] = h.boxes;
    let carried = |i: usize| -> Option<[f64; 2]> {
        let local = scenario
            .boxes
            .get(i)?
            .start
            .inverse_transform_point(h.anchor_m);
        Some(final_poses.get(i)?.transform_point(local))
    };
    let anchor = match (carried(a), carried(b)) {
        (Some(p), Some(q)) => [0.5 * (p[0] + q[0]), 0.5 * (p[1] + q[1])],
        _ => [f64::NAN; 2],
    };
    let pair = [a.min(b), a.max(b)];
    let detected_anchor_error_m = detected
        .iter()
        .find(|d| d.boxes == pair)
        .map(|d| (d.anchor[0] - anchor[0]).hypot(d.anchor[1] - anchor[1]));
    let timeline = hinge_timeline(outcome, [a, b]);
    TruthHinge {
        boxes: h.boxes,
        anchor,
        detected_anchor_error_m,
        detected_after_push: timeline.map(|t| t.0),
        pair_pushes_to_detect: timeline.map(|t| t.1),
    }
}

/// The report of a finished mission.
#[must_use]
pub fn build_report(
    site: Site<'_>,
    control: &ControlReport,
    outcome: &MissionOutcome,
    wall_time_s: f64,
    report_dir: Option<&Path>,
) -> RunReport {
    let exec = &outcome.exec;
    let boxes = exec
        .boxes
        .iter()
        .map(|b| RunBox {
            id: b.id,
            final_error_m: b.final_error_m,
            final_error_rad: b.final_error_rad,
            pushes: b.pushes,
            alpha1: b.alpha1,
            alpha2: b.alpha2,
            c: b.c_m,
            c_std: b.c_std_m,
            prediction_error_m: b.prediction_error_m,
        })
        .collect();
    let detected = detect_hinges(outcome);
    let world = match site {
        Site::World(s) => Some(s),
        Site::Lab(_) => None,
    };
    let truth = world
        .zip(control.truth_final_poses.as_ref())
        .map(|(scenario, poses)| {
            let (boxes, success) =
                truth_boxes(scenario, poses, control.truth_final_tilts_rad.as_deref());
            let hinges = scenario
                .hinges
                .iter()
                .map(|h| truth_hinge(scenario, h, poses, &detected, outcome))
                .collect();
            Truth {
                boxes,
                hinges,
                success,
            }
        });
    RunReport {
        format_version: REPORT_FORMAT_VERSION,
        scenario: site.name().to_owned(),
        lab: None,
        estimator: outcome.estimator,
        success: exec.success,
        stop: exec.reason.clone(),
        pushes: exec.pushes,
        replans: exec.replans,
        sim_time_s: control.track.sim_time_s,
        wall_time_s,
        boxes,
        hinges_detected: detected,
        pairs_learned: exec.pairs.clone(),
        calibration_error_m: outcome.calibration_error_m,
        control: ControlFigures {
            max_tracking_error_m: control.track.max_tracking_error_m,
            max_tracking_error_seq: control.track.max_tracking_error_seq,
            min_pusher_height_m: control.track.min_pusher_height_m,
            trajectories_accepted: control.trajectories_accepted,
            trajectories_refused: control.trajectories_refused,
            trajectories_done: control.trajectories_done,
            fault: control.fault.clone(),
            overruns: control.track.overruns,
            faults_taken: control.faults_taken,
        },
        truth,
        report_dir: report_dir.map(Path::to_path_buf),
        failed_planning: exec.failed_planning.as_ref().map(|c| FailedPlanning {
            reach: outcome.reach,
            case: (**c).clone(),
        }),
        config: outcome.config.clone(),
    }
}
