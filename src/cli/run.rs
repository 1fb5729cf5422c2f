//! `slp run` and `slp track`: the mission, or one scripted push, on a scenario; their printed
//! reports, exit statuses and the report directory's pictures.

use std::path::Path;
use std::process::ExitCode;

use slp_hal::PlanarPose;
use slp_planner::executor::StopReason;
use slp_sim::scenario::{LabScenario, Scenario};

use super::{EXIT_BAD_INPUT, EXIT_FAULT, EXIT_NOT_REACHED};
use crate::runtime::config::StackConfig;
use crate::runtime::lab_camera::CameraSpec;
use crate::runtime::nodes::mission::MissionOutcome;
use crate::runtime::rig::{BackendSpec, CAN_EMULATED, CAN_SIM_LAB, RigOptions, SIM_LAB_LOCKSTEP};
use crate::runtime::run::RunReport;
use crate::runtime::track::track;

#[derive(clap::Args, Debug)]
pub(crate) struct TrackArgs {
    /// A scenario file, or the name of a built-in scenario.
    #[arg(long, default_value = "three-boxes")]
    scenario: String,
    /// Print one JSON object on stdout and nothing else.
    #[arg(long)]
    json: bool,
    /// Pace the control loop by the wall clock (default: lockstep with the simulator).
    #[arg(long)]
    realtime: bool,
    /// Override the scenario's seed.
    #[arg(long)]
    seed: Option<u64>,
    /// With --realtime: do not ask for SCHED_FIFO, mlockall and core pinning.
    #[arg(long)]
    no_rt: bool,
    /// With --realtime: sleep until this many microseconds before each deadline, then spin.
    #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u64).range(0..=100_000))]
    spin_us: u64,
    /// Which arm: the rapier simulator, or the Schunk LWA3 over CAN (see --can).
    #[arg(long, value_enum, default_value_t = BackendArg::Sim)]
    backend: BackendArg,
    /// With --backend lwa3: the CAN interface (e.g. can0); `emulated` for the in-process
    /// module emulator (no boxes); `sim-lab` for the simulated lab (the emulated modules' joints
    /// are the simulator's arm, among the scenario's boxes, seen by its camera).
    #[arg(long, default_value = "emulated")]
    can: String,
    /// With --backend lwa3: the modules' motor constants (default: the bundled, unverified
    /// `config/lwa3-motors.toml`), which turn their currents into joint torques.
    #[arg(long, value_name = "FILE", value_parser = crate::cli::can::parse_motors)]
    motors: Option<Box<slp_hal::lwa3::MotorTable>>,
    /// With --backend lwa3 --can IF beside `slp sim serve --time-scale K`: run on the same
    /// slowed time, K times real time (0 < K <= 1), for a machine too slow to step the served
    /// world in real time. Never for a real arm: its modules keep real time.
    #[arg(long, default_value_t = 1.0, value_name = "K")]
    time_scale: f64,
    /// With --backend lwa3 --can IF: how long the driver waits for each module's reply before it
    /// halts the arm, microseconds of the arm's clock (default 5000).
    #[arg(long, value_name = "US", value_parser = clap::value_parser!(u64).range(1..=10_000_000))]
    ack_timeout_us: Option<u64>,
    /// The stack's configuration file: gains, IK, loop, watchdog, force, hinge detector,
    /// executor and planner (`slp config --print-defaults` writes every key with its default).
    #[arg(long, value_name = "FILE", value_parser = crate::cli::parse_config)]
    pub(crate) config: Option<Box<StackConfig>>,
}

#[derive(clap::Args, Debug)]
pub(crate) struct RunArgs {
    #[command(flatten)]
    pub(crate) track: TrackArgs,
    /// Write report.json, start.png, final.png, paths.png and learning.png to this directory
    /// (default: slp-report/<scenario>).
    #[arg(long, value_name = "DIR")]
    pub(crate) report: Option<std::path::PathBuf>,
    /// Write no report directory.
    #[arg(long, conflicts_with = "report")]
    pub(crate) no_report: bool,
    /// Bring-up: one scripted push through the nodes (no camera, no planner), e.g. on a new arm
    /// with --backend lwa3.
    #[arg(long)]
    pub(crate) scripted: bool,
    /// Record every iceoryx2 message of the run to this MCAP file (replay it with `slp replay`).
    #[arg(long, value_name = "FILE.mcap", conflicts_with = "scripted")]
    pub(crate) record: Option<std::path::PathBuf>,
    /// Inject a fault: NAME[:PARAM], several allowed (camera-drop, camera-dark, camera-noise,
    /// camera-occlude, knock, hal-stall, module-error, can-ack-lost, can-ack-late, can-corrupt,
    /// cpu-hog, bad-trajectory; see the README's operations section).
    /// With --scripted only the control node's faults apply (HAL, CAN, knock).
    #[arg(long = "fault", value_name = "NAME[:PARAM]", value_parser = parse_fault)]
    pub(crate) faults: Vec<crate::runtime::faults::FaultSpec>,
    /// The motion model each box is planned and learned with (`slp learn --estimator`'s names;
    /// the report names it).
    #[arg(long, value_enum, default_value_t = crate::cli::learn::EstimatorArg::Rls)]
    pub(crate) estimator: crate::cli::learn::EstimatorArg,
    /// What the stack knows of the table: a lab file (a scenario file whose boxes may leave out
    /// start, mass and friction). The mission and perception read only it, and perception
    /// tells the boxes apart by matching them to its boxes (by size, and start where given) at
    /// the first look; the scenario is then only the simulator's world. Default: the
    /// scenario's own sizes, goals and starts. On the arm (`--backend lwa3 --can IF`) the lab
    /// file is the table, and required.
    #[arg(long, value_name = "FILE", conflicts_with = "scripted")]
    pub(crate) lab: Option<std::path::PathBuf>,
    /// On the arm (`--backend lwa3 --can IF`): the overhead camera, a V4L2 capture device
    /// (e.g. /dev/video0; needs a build with `--features v4l2`), or `sim-lab[:INSTANCE]`, the
    /// frames of `slp sim serve` (the simulated lab in another process).
    #[arg(long, value_name = "DEV|sim-lab", conflicts_with = "scripted", value_parser = CameraSpec::parse)]
    pub(crate) camera: Option<CameraSpec>,
}

/// Refuses faults the run's backend cannot take (exit status 2), before anything starts.
fn check_faults(faults: &[crate::runtime::faults::FaultSpec], t: &TrackArgs, boxes: usize) -> bool {
    use crate::runtime::faults::Target;
    let target = match t.backend {
        BackendArg::Sim => Target::Sim { boxes },
        BackendArg::Lwa3 if t.can == CAN_EMULATED => Target::EmulatedLwa3,
        BackendArg::Lwa3 if t.can == CAN_SIM_LAB => Target::SimLab { boxes },
        BackendArg::Lwa3 => Target::RealArm,
    };
    match crate::runtime::faults::check_target(faults, target) {
        Ok(()) => true,
        Err(e) => {
            eprintln!("slp: {e}");
            false
        }
    }
}

fn parse_fault(s: &str) -> Result<crate::runtime::faults::FaultSpec, String> {
    crate::runtime::faults::FaultSpec::parse(s).map_err(|e| e.why)
}

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum BackendArg {
    /// The rapier simulator.
    Sim,
    /// The Schunk LWA3 over CAN.
    Lwa3,
}

pub(crate) fn run_track(
    args: &TrackArgs,
    is_run: bool,
    faults: &[crate::runtime::faults::FaultSpec],
) -> ExitCode {
    let scenario = match Scenario::resolve(&args.scenario) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("slp: {e}");
            return ExitCode::from(EXIT_BAD_INPUT);
        }
    };
    if !check_faults(faults, args, scenario.boxes.len()) || !check_arm_options(args) {
        return ExitCode::from(EXIT_BAD_INPUT);
    }
    if is_run && !args.json {
        crate::runtime::logs::node_log!(
            "run",
            "--scripted: one scripted push of box 0 of {} through the control node (no camera, no planner)",
            scenario.name
        );
    }
    let opts = track_options(args);
    let result = if is_run {
        let node_opts = crate::runtime::nodes::NodeOptions {
            faults: faults.to_vec(),
            ..crate::runtime::nodes::NodeOptions::for_run(opts.clone())
        };
        crate::runtime::nodes::run_threads(&scenario, &node_opts).map_err(anyhow::Error::from)
    } else {
        track(&scenario, &opts)
    };
    match result {
        Ok((report, summary)) => {
            if args.json {
                if let Err(code) = crate::cli::print_json(&report) {
                    return code;
                }
            } else {
                println!("scenario            {}", report.scenario);
                println!("backend             {}", report.backend);
                println!("pacing              {}", report.pacing);
                println!("pushed edge         {}", report.pushed_edge);
                println!(
                    "max tracking error  {:.3} mm",
                    report.max_tracking_error_m * 1e3
                );
                println!(
                    "min pusher height   {:.2} mm",
                    report.min_pusher_height_m * 1e3
                );
                if let (Some(d), Some(r)) = (report.box_displacement_m, report.box_rotation_rad) {
                    println!("box displacement    {:.1} mm", d * 1e3);
                    println!("box rotation        {:.2} deg", r.to_degrees());
                }
                println!("loop rate           {:.1} Hz", report.loop_rate_hz);
                println!("overruns            {}", report.overruns);
                println!(
                    "period error p99    {:.1} us (max {:.1} us)",
                    report.p99_period_error_us, report.max_period_error_us
                );
                println!(
                    "compute per tick    p50 {:.1} us, p99 {:.1} us, max {:.1} us (tick {})",
                    summary.compute.p50_us,
                    summary.compute.p99_us,
                    summary.compute.max_us,
                    summary.compute_max_tick
                );
                println!("time scale          {:.3}", report.time_scale);
                println!("sim time            {:.3} s", report.sim_time_s);
                println!("wall time           {:.3} s", report.wall_time_s);
                println!("real-time settings  {}", report.rt);
            }
            if let Some(fault) = &summary.fault {
                eprintln!("slp: {fault}");
                return ExitCode::from(EXIT_FAULT);
            }
            if summary.trajectories_done == 0 {
                eprintln!(
                    "slp: the push did not complete: {}",
                    summary
                        .last_rejection
                        .as_deref()
                        .unwrap_or("no trajectory finished")
                );
                return ExitCode::from(EXIT_NOT_REACHED);
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("slp: {e:#}");
            ExitCode::from(EXIT_FAULT)
        }
    }
}

/// The arm's options that cannot go together, refused with a message: `--motors` beside the
/// simulator's arm (it belongs to the LWA3), `--realtime` on the simulated lab (lockstep only).
fn check_arm_options(args: &TrackArgs) -> bool {
    let ok = args.motors.is_none() || args.backend == BackendArg::Lwa3;
    if !ok {
        eprintln!("slp: {}", crate::cli::can::MOTORS_NEED_LWA3);
    }
    let lab_ok = !(args.realtime && args.backend == BackendArg::Lwa3 && args.can == CAN_SIM_LAB);
    if !lab_ok {
        eprintln!("slp: {SIM_LAB_LOCKSTEP}");
    }
    let on_can =
        args.backend == BackendArg::Lwa3 && args.can != CAN_EMULATED && args.can != CAN_SIM_LAB;
    let scale_ok = if !(args.time_scale > 0.0 && args.time_scale <= 1.0) {
        eprintln!(
            "slp: --time-scale {}: must be above 0 and at most 1",
            args.time_scale
        );
        false
    } else if (args.time_scale != 1.0 || args.ack_timeout_us.is_some()) && !on_can {
        eprintln!(
            "slp: --time-scale and --ack-timeout-us are only for the LWA3 on a CAN interface \
             (--time-scale beside `slp sim serve --time-scale`; the simulator and the in-process \
             lab run in lockstep)"
        );
        false
    } else {
        true
    };
    ok && lab_ok && scale_ok
}

fn track_options(args: &TrackArgs) -> RigOptions {
    RigOptions {
        motors: args.motors.as_deref().copied(),
        realtime: args.realtime,
        seed: args.seed,
        request_rt: !args.no_rt,
        spin_us: args.spin_us,
        time_scale: args.time_scale,
        ack_timeout_ns: args.ack_timeout_us.map(|us| us * 1_000),
        config: args.config.as_deref().cloned().unwrap_or_default(),
        backend: match args.backend {
            BackendArg::Sim => BackendSpec::Sim,
            BackendArg::Lwa3 => BackendSpec::Lwa3 {
                can: args.can.clone(),
            },
        },
    }
}

/// What `slp run` runs on, from its arguments.
enum RunSite {
    /// A simulated world (the simulator, the simulated lab): its scenario, and the lab file the
    /// stack knows it from when `--lab` gives one.
    World(Scenario, Option<LabScenario>),
    /// The arm on a CAN interface with a lab's camera: the lab file.
    Lab(LabScenario, CameraSpec),
}

impl RunSite {
    /// The site's scenario or lab file (for the stack), its box count and its name.
    fn of(args: &RunArgs) -> Result<Self, String> {
        let t = &args.track;
        let lab = args
            .lab
            .as_deref()
            .map(LabScenario::load)
            .transpose()
            .map_err(|e| format!("--lab: {e}"))?;
        let real_arm =
            t.backend == BackendArg::Lwa3 && t.can != CAN_EMULATED && t.can != CAN_SIM_LAB;
        if real_arm {
            let Some(lab) = lab else {
                return Err(format!(
                    "the mission on the arm on {} needs a lab file (--lab FILE: the table, the \
                     boxes' sizes and goals; `slp check --lab FILE` validates one)",
                    t.can
                ));
            };
            let Some(camera) = args.camera.clone() else {
                return Err(format!(
                    "the mission on the arm on {} needs the overhead camera: --camera /dev/videoN \
                     (a V4L2 device), or --camera sim-lab beside `slp sim serve --can {}`",
                    t.can, t.can
                ));
            };
            if let CameraSpec::Device(device) = &camera
                && cfg!(not(feature = "v4l2"))
            {
                return Err(crate::runtime::nodes::perception::no_v4l2_build(device));
            }
            if args.record.is_some() {
                return Err(
                    "--record: a run on the arm is not recorded (a recording is replayed \
                            against its scenario in the simulator)"
                        .to_owned(),
                );
            }
            return Ok(Self::Lab(lab, camera));
        }
        if let Some(camera) = &args.camera {
            return Err(format!(
                "--camera {camera}: a lab's camera is for the arm on a CAN interface (--backend \
                 lwa3 --can IF); the simulator and the in-process simulated lab render their own \
                 frames"
            ));
        }
        if !track_options(t).backend.has_scene() {
            return Err(format!(
                "the mission needs the overhead camera; the emulated modules have no table to \
                 see: use the simulated lab (`--backend lwa3 --can {CAN_SIM_LAB}`), or on an arm \
                 `--can IF --camera DEV --lab FILE`; for a bring-up push `slp run --scripted \
                 --backend lwa3` or `slp track --backend lwa3`"
            ));
        }
        let scenario = Scenario::resolve(&t.scenario).map_err(|e| e.to_string())?;
        Ok(Self::World(scenario, lab))
    }

    fn name(&self) -> &str {
        match self {
            Self::World(s, _) => &s.name,
            Self::Lab(l, _) => &l.name,
        }
    }

    fn boxes(&self) -> usize {
        match self {
            Self::World(s, _) => s.boxes.len(),
            Self::Lab(l, _) => l.boxes.len(),
        }
    }
}

pub(crate) fn run_mission(args: &RunArgs) -> ExitCode {
    let t = &args.track;
    if !check_arm_options(t) {
        return ExitCode::from(EXIT_BAD_INPUT);
    }
    let site = match RunSite::of(args) {
        Ok(site) => site,
        Err(e) => {
            eprintln!("slp: {e}");
            return ExitCode::from(EXIT_BAD_INPUT);
        }
    };
    if !check_faults(&args.faults, t, site.boxes()) {
        return ExitCode::from(EXIT_BAD_INPUT);
    }
    let estimator = match args.estimator.for_mission() {
        Ok(e) => e,
        Err(why) => {
            eprintln!("slp: {why}");
            return ExitCode::from(EXIT_BAD_INPUT);
        }
    };
    let report_dir = if args.no_report {
        None
    } else {
        Some(args.report.clone().unwrap_or_else(|| {
            std::path::Path::new("slp-report").join(site.name().replace(['/', '\\'], "_"))
        }))
    };
    if let Some(dir) = &report_dir
        && let Err(e) = std::fs::create_dir_all(dir)
    {
        eprintln!(
            "slp: cannot create the report directory {}: {e}",
            dir.display()
        );
        return ExitCode::from(EXIT_BAD_INPUT);
    }
    // With --json the report is the output: no node log lines, no progress.
    crate::runtime::nodes::set_quiet(t.json);
    if !t.json {
        eprintln!(
            "slp run: {} ({} boxes) {}: calibrate, observe, plan, push, learn",
            site.name(),
            site.boxes(),
            match (&site, t.backend) {
                (RunSite::Lab(..), _) => "on the arm",
                (RunSite::World(..), BackendArg::Lwa3) => "on the simulated lab",
                (RunSite::World(..), BackendArg::Sim) => "in the simulator",
            }
        );
    }
    let opts = crate::runtime::run::RunOptions {
        rig: track_options(t),
        progress: !t.json,
        report_dir: report_dir.clone(),
        record: args
            .record
            .as_deref()
            .map(|p| crate::runtime::record::RecordSpec::for_cli(p, &t.scenario)),
        faults: args.faults.clone(),
        estimator,
        lab: match &site {
            RunSite::World(_, lab) => lab.clone(),
            RunSite::Lab(..) => None,
        },
        camera: match &site {
            RunSite::Lab(_, camera) => Some(camera.clone()),
            RunSite::World(..) => None,
        },
        ..crate::runtime::run::RunOptions::default()
    };
    let ran = match &site {
        RunSite::World(s, _) => {
            crate::runtime::run::run(crate::runtime::run::Site::World(s), &opts)
        }
        RunSite::Lab(l, _) => crate::runtime::run::run(crate::runtime::run::Site::Lab(l), &opts),
    };
    match ran {
        Ok((report, outcome)) => {
            let mut report_failed = false;
            if let Some(dir) = &report_dir
                && let Err(e) = match &site {
                    RunSite::World(s, lab) => write_report_dir(
                        dir,
                        Some(s),
                        &lab.clone().unwrap_or_else(|| s.lab()),
                        &report,
                        &outcome,
                    ),
                    RunSite::Lab(l, _) => write_report_dir(dir, None, l, &report, &outcome),
                }
            {
                // The run's result is still printed below: a report that could not be drawn
                // must not lose it.
                eprintln!("slp: writing the report to {}: {e:#}", dir.display());
                report_failed = true;
            }
            if t.json {
                if let Err(code) = crate::cli::print_json(&report) {
                    return code;
                }
            } else {
                print!("{}", format_text(&report));
            }
            if report_failed {
                return ExitCode::from(EXIT_FAULT);
            }
            ExitCode::from(exit_code(&report))
        }
        Err(e) => {
            eprintln!("slp: {e}");
            ExitCode::from(EXIT_FAULT)
        }
    }
}

/// The exit status of `scenario-format.md` for a run's report.
#[must_use]
pub fn exit_code(r: &RunReport) -> u8 {
    super::mission_exit_code(&r.stop, r.success, r.control.fault.is_some())
}

/// The terminal summary of a run.
#[must_use]
pub fn format_text(r: &RunReport) -> String {
    use std::fmt::Write as _;
    let mut out = String::new();
    let _ = writeln!(out, "scenario            {}", r.scenario);
    if let Some(lab) = &r.lab {
        let _ = writeln!(out, "lab file            {lab}");
    }
    let _ = writeln!(
        out,
        "result              {}",
        if r.success {
            "every box at its goal".to_owned()
        } else {
            format!("goal NOT reached: {}", stop_sentence(&r.stop))
        }
    );
    let _ = writeln!(out, "pushes              {}", r.pushes);
    let _ = writeln!(out, "replans             {}", r.replans);
    if let Some(c) = r.calibration_error_m {
        let _ = writeln!(out, "calibration error   {:.2} mm", c * 1e3);
    }
    for b in &r.boxes {
        let _ = writeln!(
            out,
            "box {}               error {:.1} mm {:.1} deg, {} pushes, c {:.1} mm{}, last prediction error {}",
            b.id,
            b.final_error_m * 1e3,
            b.final_error_rad.to_degrees(),
            b.pushes,
            b.c * 1e3,
            b.c_std
                .map_or(String::new(), |s| format!(" +- {:.1}", s * 1e3)),
            b.prediction_error_m
                .map_or("-".to_owned(), |e| format!("{:.1} mm", e * 1e3)),
        );
    }
    for p in &r.pairs_learned {
        let [a, b] = p.boxes;
        let _ = writeln!(
            out,
            "pair {a}-{b}            c {:.1} mm (box {a}), {:.1} mm (box {b}); box {b}'s friction load {:.2} times box {a}'s (x/ {:.2}), {} pushes",
            p.c_m[0] * 1e3,
            p.c_m[1] * 1e3,
            p.load_ratio,
            p.ln_load_ratio_std.exp(),
            p.pushes
        );
    }
    if let Some(t) = &r.truth {
        for b in &t.boxes {
            let _ = writeln!(
                out,
                "truth box {}         error {:.1} mm {:.1} deg (friction {:.2}){}",
                b.id,
                b.final_error_m * 1e3,
                b.final_error_rad.to_degrees(),
                b.friction,
                if b.final_tilt_rad > 2f64.to_radians() {
                    format!(", tilted {:.1} deg", b.final_tilt_rad.to_degrees())
                } else {
                    String::new()
                }
            );
        }
    }
    let _ = writeln!(
        out,
        "control             max tracking error {:.2} mm{}, min pusher height {:.1} mm, {} trajectories",
        r.control.max_tracking_error_m * 1e3,
        r.control
            .max_tracking_error_seq
            .map_or_else(String::new, |k| format!(" (trajectory {k})")),
        r.control.min_pusher_height_m * 1e3,
        r.control.trajectories_done
    );
    let _ = writeln!(out, "sim time            {:.1} s", r.sim_time_s);
    let _ = writeln!(out, "wall time           {:.1} s", r.wall_time_s);
    if let Some(d) = &r.report_dir {
        let _ = writeln!(out, "report              {}", d.display());
    }
    out
}

/// A sentence for a stop reason.
#[must_use]
pub fn stop_sentence(s: &StopReason) -> String {
    match s {
        StopReason::Success => "success".into(),
        StopReason::PushBudget => "the push budget is spent".into(),
        StopReason::NoPlan { message } => format!("no plan found: {message}"),
        StopReason::LostBox { id } => format!("perception lost box {id}"),
        StopReason::Fault { message } => format!("fault: {message}"),
        StopReason::Stopped { message } => format!("stopped: {message}"),
    }
}

/// `pushes.png` of a run: its push log refitted by the estimator it planned with (as
/// `slp learn --from` would), each push's start, observed and predicted end. Nothing for a run
/// without pushes.
///
/// # Errors
/// A fit or picture that fails.
pub fn write_pushes_picture(dir: &Path, outcome: &MissionOutcome) -> anyhow::Result<()> {
    if outcome.push_log.is_empty() {
        return Ok(());
    }
    let kind = slp_planner::EstimatorKind::ALL
        .into_iter()
        .find(|k| k.name() == outcome.estimator)
        .unwrap_or(slp_planner::EstimatorKind::Rls);
    let (fitted, _) =
        crate::cli::learn_from::fit(kind, &outcome.push_log).map_err(anyhow::Error::msg)?;
    crate::cli::pushes_png::write_pushes_png(&dir.join("pushes.png"), &outcome.push_log, &fitted)?;
    Ok(())
}

/// `start.png` and `final.png`: the simulator's world at the start and at the end, rendered by
/// the simulated camera, with what the mission observed and the goal outlines projected by the
/// same camera.
fn write_camera_views(
    dir: &Path,
    scenario: &Scenario,
    report: &RunReport,
    outcome: &MissionOutcome,
    goals: &[(PlanarPose, [f64; 3])],
    size_of: &dyn Fn(usize) -> [f64; 3],
) -> anyhow::Result<()> {
    use anyhow::Context as _;
    use slp_hal::Camera as _;

    let exec = &outcome.exec;
    let mut camera = slp_sim::SimCamera::for_scenario(scenario)?;
    let scene_of = |poses: &[PlanarPose]| slp_sim::Scene {
        boxes: scenario
            .boxes
            .iter()
            .zip(poses)
            .map(|(b, p)| slp_sim::camera::SceneBox {
                pose: *p,
                size_m: b.size_m,
                base_z_m: 0.0,
            })
            .collect(),
        pusher: None,
        stamp_ns: 0,
    };
    let starts: Vec<PlanarPose> = scenario.boxes.iter().map(|b| b.start).collect();
    let finals: Vec<PlanarPose> = report
        .truth
        .as_ref()
        .map(|t| t.boxes.iter().map(|b| b.final_pose).collect())
        .unwrap_or_else(|| exec.final_observation.clone());
    for (name, world, seen) in [
        ("start.png", &starts, &exec.first_observation),
        ("final.png", &finals, &exec.final_observation),
    ] {
        camera.set_scene(scene_of(world));
        let mut frame = slp_hal::GrayFrame::default();
        camera.capture(&mut frame)?;
        let img = slp_perception::identify::frame_to_image(&frame)?;
        let model = *camera.model();
        let project = move |p: [f64; 3]| model.project(&nalgebra::Vector3::new(p[0], p[1], p[2]));
        let observed: Vec<(PlanarPose, [f64; 3])> = seen
            .iter()
            .enumerate()
            .map(|(i, p)| (*p, size_of(i)))
            .collect();
        let path = dir.join(name);
        crate::cli::report_png::write_camera_png(&path, &img, &project, &observed, goals)
            .with_context(|| format!("drawing {}", path.display()))?;
    }
    Ok(())
}

/// Writes `report.json` and the pictures into `dir`: `start.png` and `final.png` (the camera's
/// view with the goals outlined and the boxes as the robot saw them, like the paper's Fig. 8),
/// `paths.png` (each box's observed path beside the planned ones over the table),
/// `learning.png` (the learned `c` and the prediction error per push), `pushes.jsonl` (the
/// pushes as a push log, for `slp learn --from`) and `pushes.png` (that log refitted by the run's
/// estimator, push by push: [`write_pushes_picture`]).
///
/// # Errors
/// When a file cannot be written or a picture cannot be drawn.
pub fn write_report_dir(
    dir: &Path,
    world: Option<&Scenario>,
    lab: &LabScenario,
    report: &RunReport,
    outcome: &MissionOutcome,
) -> anyhow::Result<()> {
    use anyhow::Context as _;

    let json = serde_json::json!({
        "format_version": crate::runtime::run::REPORT_FORMAT_VERSION,
        "run": report,
        "mission": outcome,
    });
    let path = dir.join("report.json");
    std::fs::write(&path, serde_json::to_string_pretty(&json)?)
        .with_context(|| format!("writing {}", path.display()))?;
    let path = dir.join("pushes.jsonl");
    std::fs::write(&path, slp_planner::push_log::to_jsonl(&outcome.push_log)?)
        .with_context(|| format!("writing {}", path.display()))?;
    write_pushes_picture(dir, outcome)?;

    let exec = &outcome.exec;
    let size_of = |i: usize| -> [f64; 3] {
        outcome
            .measured_sizes_m
            .get(i)
            .copied()
            .unwrap_or(lab.boxes[i].size_m)
    };
    let goals: Vec<(PlanarPose, [f64; 3])> = lab.boxes.iter().map(|b| (b.goal, b.size_m)).collect();
    if let Some(scenario) = world {
        write_camera_views(dir, scenario, report, outcome, &goals, &size_of)?;
    }

    // Top view: observed paths and plans.
    let n = lab.boxes.len();
    let boxes = (0..n)
        .map(|i| {
            let mut observed: Vec<PlanarPose> =
                exec.first_observation.get(i).copied().into_iter().collect();
            observed.extend(exec.history.iter().filter_map(|h| h.after.get(i).copied()));
            let planned = exec
                .plans
                .iter()
                .map(|plan| {
                    let mut v: Vec<PlanarPose> = plan.start.get(i).copied().into_iter().collect();
                    v.extend(plan.steps.iter().filter_map(|s| s.config.get(i).copied()));
                    v
                })
                .collect();
            let s = size_of(i);
            crate::cli::report_png::BoxPaths {
                id: i,
                size_m: [s[0], s[1]],
                start: exec
                    .first_observation
                    .get(i)
                    .copied()
                    .or(lab.boxes[i].start)
                    .unwrap_or(lab.boxes[i].goal),
                goal: lab.boxes[i].goal,
                observed,
                planned,
            }
        })
        .collect();
    let [x0, y0, x1, y1] = lab.table.bounds();
    let path = dir.join("paths.png");
    crate::cli::report_png::write_paths_png(
        &path,
        &crate::cli::report_png::PathsInput {
            table_m: [x0, x1, y0, y1],
            boxes,
        },
    )
    .with_context(|| format!("drawing {}", path.display()))?;

    let learning = crate::cli::report_png::LearningInput {
        boxes: exec
            .boxes
            .iter()
            .map(|b| crate::cli::report_png::BoxLearning {
                id: b.id,
                points: b
                    .learning
                    .iter()
                    .map(crate::cli::report_png::LearningPoint::from)
                    .collect(),
            })
            .collect(),
    };
    let path = dir.join("learning.png");
    if learning.boxes.iter().all(|b| b.points.is_empty()) {
        // No push was learned from (the run ended first, or every push was exploratory): no
        // curve to draw, and an old picture from an earlier run must not stand for this one.
        match std::fs::remove_file(&path) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(e).with_context(|| format!("removing {}", path.display())),
        }
        return Ok(());
    }
    crate::cli::report_png::write_learning_png(&path, &learning)
        .with_context(|| format!("drawing {}", path.display()))?;
    Ok(())
}
