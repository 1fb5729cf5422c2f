//! `slp perceive`: calibrate the simulated overhead camera by moving the pusher with the real
//! control stack to k points, capture the start configuration, identify the boxes and print each
//! one in world coordinates beside the simulator's truth, with the errors. `--image` writes the
//! frame with the detected rectangles and their ids drawn on it; `--save-frame` and
//! `--save-calibration` keep the raw frame and the calibration for `--from-image IN.png
//! --calibration CAL.json`, which runs the same pipeline on an image file (PNG or JPEG, told apart
//! by content). With a saved calibration the frames can also come from the lab's cameras:
//! `--camera /dev/videoN` (a V4L2 device; only in a build with the `v4l2` feature) or
//! `--camera-folder DIR` (the PNG and JPEG files of a folder in name order, a lab session
//! replayed at a desk); `--frames N` identifies N frames, one report each.
//!
//! The robot's side sees only what a real one would: the pusher's position from forward
//! kinematics of the measured joints, and camera frames. The simulator's truth is read only for
//! the error columns of the report.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use serde::Serialize;
use slp_control::controller::{ControllerConfig, check_trajectory};
use slp_control::ik::{IkSolver, IkTarget};
use slp_control::kinematics::Kinematics;
use slp_control::runner::{Pacing, Runner, RunnerCommand, RunnerConfig};
use slp_control::{Controller, Trajectory};
use slp_hal::{
    Arm, ArmState, BoxFootprint, Camera, CartesianWaypoint, GrayFrame, JointVec, Limited,
};
use slp_perception::calib::{MarkerConfig, find_marker};
use slp_perception::cameras::{CameraError, FolderCamera, FolderConfig};
use slp_perception::identify::{Identification, Rejection, frame_to_image};
use slp_perception::{
    Box3, Calibration, Correspondence, FitConfig, Identifier, IdentifyConfig, fit_box,
    identify_image, rect_to_plane,
};
use slp_sim::scenario::Scenario;
use slp_sim::{Scene, Sim, SimArm, SimCamera, SimConfig};

use crate::cli::{EXIT_BAD_INPUT, EXIT_FAULT, EXIT_NOT_REACHED};
use crate::runtime::calibration::{calibration_plane_z_m, calibration_targets};
use crate::runtime::config::StackConfig;
use crate::runtime::rig::{model_with_pusher, seeded_ik};

/// The perception accuracy targets: centre 2 mm, heading 1 degree, sides 3 mm.
const TARGET_POSITION_M: f64 = 0.002;
const TARGET_ANGLE_RAD: f64 = 1.0 * std::f64::consts::PI / 180.0;
const TARGET_SIZE_M: f64 = 0.003;

/// Pusher speed between calibration points, m/s.
const CAL_SPEED_M_S: f64 = 0.15;

/// Arguments of `slp perceive`.
#[derive(clap::Args, Debug, Clone)]
#[command(group(
    clap::ArgGroup::new("frame_source")
        .args(["from_image", "camera", "camera_folder"])
        .multiple(false)
))]
pub struct PerceiveArgs {
    /// A scenario file, or the name of a built-in scenario.
    #[arg(long, default_value = "three-boxes")]
    pub scenario: String,
    /// Print one JSON object on stdout and nothing else (one per line, JSON Lines, for several
    /// frames).
    #[arg(long)]
    pub json: bool,
    /// Write the camera frame with the detected rectangles and ids to this PNG (for several
    /// frames, OUT-0000.png, OUT-0001.png, ...).
    #[arg(long, value_name = "OUT.png")]
    pub image: Option<PathBuf>,
    /// Write the raw camera frame (grey, what `--from-image` reads) to this PNG (numbered like
    /// `--image` for several frames).
    #[arg(long, value_name = "FRAME.png")]
    pub save_frame: Option<PathBuf>,
    /// Save the calibration as JSON (for `--from-image ... --calibration`).
    #[arg(long, value_name = "CAL.json")]
    pub save_calibration: Option<PathBuf>,
    /// Run the pipeline on an image file (PNG or JPEG) instead of the simulator (needs
    /// --calibration).
    #[arg(long, value_name = "IN.png", requires = "calibration")]
    pub from_image: Option<PathBuf>,
    /// Run the pipeline on frames of a V4L2 camera at the calibration's resolution (needs
    /// --calibration and a build with the `v4l2` feature).
    #[arg(long, value_name = "/dev/videoN", requires = "calibration")]
    pub camera: Option<PathBuf>,
    /// Run the pipeline on the PNG and JPEG files of a folder, in name order (needs
    /// --calibration).
    #[arg(long, value_name = "DIR", requires = "calibration")]
    pub camera_folder: Option<PathBuf>,
    /// Frames to identify with --camera (default 1) or --camera-folder (default: every file).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..))]
    pub frames: Option<u32>,
    /// A calibration saved by --save-calibration.
    #[arg(long, value_name = "CAL.json", requires = "frame_source")]
    pub calibration: Option<PathBuf>,
}

/// `calibration` in the JSON report.
#[derive(Debug, Clone, Serialize)]
pub struct CalibrationReport {
    /// The better plane map on the held-out points: "affine" or "homography".
    pub map: &'static str,
    /// That map's RMS error on the held-out points, m.
    pub residual_m: f64,
    /// Largest distance between the affine map and the projective camera at the image corners,
    /// on the calibration plane, m.
    pub affine_corner_error_m: Option<f64>,
    /// The affine map's held-out RMS error, m.
    pub affine_residual_m: f64,
    /// The homography's held-out RMS error, m.
    pub homography_residual_m: Option<f64>,
    /// The projective camera's held-out RMS reprojection error, px.
    pub projective_residual_px: Option<f64>,
    /// Height of the calibration plane, m.
    pub plane_z_m: f64,
    /// Points fitted and held out.
    pub points: usize,
    /// Points held out.
    pub held_out: usize,
    /// How boxes are placed in the world: "projective-3d" (each box fitted in 3D with the full
    /// camera) or the plane map's name.
    pub box_model: &'static str,
}

/// One box in the JSON report.
#[derive(Debug, Clone, Serialize)]
pub struct BoxReport {
    /// Id (detection order, left to right in the image).
    pub id: usize,
    /// World centre x, m.
    pub x: f64,
    /// World centre y, m.
    pub y: f64,
    /// Orientation, rad, in (-pi/2, pi/2].
    pub theta: f64,
    /// Length, m.
    pub length: f64,
    /// Breadth, m.
    pub breadth: f64,
    /// Height, m (from the 3D fit; null with a plane map only).
    pub height: Option<f64>,
    /// Whether a side face constrained the height (else the prior did).
    pub height_observed: Option<bool>,
    /// Image centre, px.
    pub image_center_px: [f64; 2],
    /// Image orientation, rad.
    pub image_theta: f64,
    /// Image length and breadth, px.
    pub image_size_px: [f64; 2],
    /// The same box through the chosen plane map (what the paper's pipeline gives); in the JSON,
    /// flat with `breadth_m` for its `width_m`.
    #[serde(serialize_with = "slp_perception::serialize_plane_box")]
    pub plane: BoxFootprint,
    /// Simulator only: the scenario index of the nearest true box.
    pub truth_index: Option<usize>,
    /// Simulator only: centre error, m.
    pub error_m: Option<f64>,
    /// Simulator only: orientation error modulo the rectangle's symmetry, rad.
    pub error_rad: Option<f64>,
    /// Simulator only: the larger of the length and breadth errors, m.
    pub size_error_m: Option<f64>,
    /// Simulator only: height error, m.
    pub height_error_m: Option<f64>,
    /// Simulator only: the plane map's centre error, m.
    pub plane_error_m: Option<f64>,
}

/// The whole JSON report.
#[derive(Debug, Clone, Serialize)]
pub struct PerceiveReport {
    /// Scenario name, or the image file.
    pub source: String,
    /// The calibration.
    pub calibration: CalibrationReport,
    /// Detected boxes.
    pub boxes: Vec<BoxReport>,
    /// Candidates identification dropped, with reasons.
    pub rejections: Vec<Rejection>,
    /// Simulator only: scenario indices of true boxes nothing was matched to.
    pub missed: Vec<usize>,
    /// Simulator only: every box found and within the accuracy targets (2 mm, 1 deg, 3 mm).
    pub within_targets: Option<bool>,
    /// Calibration points the arm could not reach (refused by the trajectory check).
    pub unreachable_points: Vec<[f64; 3]>,
}

/// `--camera` in a binary built without the `v4l2` feature.
#[derive(Debug, thiserror::Error)]
#[error(
    "`--camera {}`: this slp was built without V4L2 support; rebuild it with \
     `cargo build --release --features v4l2` (which needs libclang, Debian: libclang-dev), or \
     replay saved frames with --camera-folder DIR",
    device.display()
)]
struct NoV4l2Build {
    device: PathBuf,
}

/// Runs `slp perceive`.
#[must_use]
pub fn run(args: &PerceiveArgs) -> ExitCode {
    let result = match (
        &args.from_image,
        &args.camera,
        &args.camera_folder,
        &args.calibration,
    ) {
        (Some(img), _, _, Some(cal)) => from_image(args, img, cal).map(|r| vec![r]),
        (_, Some(dev), _, Some(cal)) => from_v4l2(args, dev, cal),
        (_, _, Some(dir), Some(cal)) => from_folder(args, dir, cal),
        _ => match Scenario::resolve(&args.scenario) {
            Ok(s) => in_simulator(args, &s).map(|r| vec![r]),
            Err(e) => {
                eprintln!("slp: {e}");
                return ExitCode::from(EXIT_BAD_INPUT);
            }
        },
    };
    match result {
        Ok(reports) => {
            let mut text = String::new();
            for (k, report) in reports.iter().enumerate() {
                if args.json {
                    // One report pretty-printed; several as JSON Lines.
                    let encoded = if reports.len() == 1 {
                        serde_json::to_string_pretty(report)
                    } else {
                        serde_json::to_string(report)
                    };
                    match encoded {
                        Ok(s) => text += &(s + "\n"),
                        Err(e) => {
                            eprintln!("slp: cannot encode the report: {e}");
                            return ExitCode::from(EXIT_FAULT);
                        }
                    }
                } else {
                    if k > 0 {
                        text.push('\n');
                    }
                    text += &format_text(report);
                }
            }
            // A closed pipe (`| head`) is the reader's choice, not a fault.
            let _ = std::io::Write::write_all(&mut std::io::stdout().lock(), text.as_bytes());
            if reports.iter().any(|r| r.within_targets == Some(false)) {
                ExitCode::from(EXIT_NOT_REACHED)
            } else {
                ExitCode::SUCCESS
            }
        }
        Err(e) => {
            eprintln!("slp: {e:#}");
            let bad_input = e.chain().any(|c| {
                c.downcast_ref::<slp_perception::PerceptionError>()
                    .is_some_and(|p| {
                        matches!(
                            p,
                            slp_perception::PerceptionError::Decode { .. }
                                | slp_perception::PerceptionError::BadCalibration { .. }
                                | slp_perception::PerceptionError::WrongSize { .. }
                        )
                    })
                    // A camera that cannot be opened or delivers bad frames is bad input; one
                    // that stops answering or flags its frames is a fault.
                    || c.downcast_ref::<CameraError>().is_some_and(|e| {
                        !matches!(
                            e,
                            CameraError::Timeout { .. } | CameraError::CorruptFrame { .. }
                        )
                    })
                    || c.downcast_ref::<NoV4l2Build>().is_some()
                    || c.downcast_ref::<std::io::Error>().is_some()
            });
            ExitCode::from(if bad_input {
                EXIT_BAD_INPUT
            } else {
                EXIT_FAULT
            })
        }
    }
}

fn format_text(r: &PerceiveReport) -> String {
    use std::fmt::Write as _;
    let mut out = String::new();
    let c = &r.calibration;
    let _ = writeln!(out, "source              {}", r.source);
    let _ = writeln!(
        out,
        "calibration         {} points ({} held out), plane z = {:.3} m",
        c.points, c.held_out, c.plane_z_m
    );
    let _ = writeln!(
        out,
        "  affine            held-out RMS {:.2} mm, error at the image corners {}",
        c.affine_residual_m * 1e3,
        c.affine_corner_error_m
            .map_or_else(|| "n/a".to_owned(), |e| format!("{:.2} mm", e * 1e3))
    );
    if let Some(h) = c.homography_residual_m {
        let _ = writeln!(out, "  homography        held-out RMS {:.2} mm", h * 1e3);
    }
    if let Some(p) = c.projective_residual_px {
        let _ = writeln!(out, "  projective        held-out RMS {p:.3} px");
    }
    let _ = writeln!(
        out,
        "  better plane map  {} ({:.2} mm); boxes placed by {}",
        c.map,
        c.residual_m * 1e3,
        c.box_model
    );
    let _ = writeln!(
        out,
        "{:>3} {:>8} {:>8} {:>8} {:>7} {:>7} {:>6} | {:>6} {:>7} {:>6} {:>6} | {:>8}",
        "id",
        "x mm",
        "y mm",
        "th deg",
        "l mm",
        "b mm",
        "h mm",
        "err mm",
        "err deg",
        "siz mm",
        "h err",
        "plane mm"
    );
    for b in &r.boxes {
        let f = |v: Option<f64>, k: f64, p: usize| {
            v.map_or_else(|| "-".to_owned(), |v| format!("{:.*}", p, v * k))
        };
        let _ = writeln!(
            out,
            "{:>3} {:>8.1} {:>8.1} {:>8.2} {:>7.1} {:>7.1} {:>6} | {:>6} {:>7} {:>6} {:>6} | {:>8}",
            b.id,
            b.x * 1e3,
            b.y * 1e3,
            b.theta.to_degrees(),
            b.length * 1e3,
            b.breadth * 1e3,
            f(b.height, 1e3, 1),
            f(b.error_m, 1e3, 2),
            f(b.error_rad, 180.0 / std::f64::consts::PI, 3),
            f(b.size_error_m, 1e3, 2),
            f(b.height_error_m, 1e3, 1),
            f(b.plane_error_m, 1e3, 2),
        );
    }
    for rej in &r.rejections {
        let _ = writeln!(
            out,
            "rejected at ({:.0}, {:.0}) px: {:?}",
            rej.center_px[0], rej.center_px[1], rej.reason
        );
    }
    if !r.missed.is_empty() {
        let _ = writeln!(out, "missed true boxes   {:?}", r.missed);
    }
    if !r.unreachable_points.is_empty() {
        let _ = writeln!(out, "unreachable points  {:?}", r.unreachable_points);
    }
    if let Some(ok) = r.within_targets {
        let _ = writeln!(
            out,
            "within targets      {} (position 2 mm, orientation 1 deg, size 3 mm)",
            if ok { "yes" } else { "NO" }
        );
    }
    out
}

/// The arm, its camera and what the robot knows, between control runs.
struct Rig {
    /// `None` only while the arm is inside the control thread.
    arm: Option<Limited<SimArm>>,
    kin: Kinematics,
    ik: IkSolver,
    cfg: ControllerConfig,
    camera: SimCamera,
    scenario: Scenario,
    q: JointVec,
    yaw: f64,
}

impl Rig {
    fn new(scenario: &Scenario) -> Result<Self> {
        let model = model_with_pusher(scenario.pusher.radius_m)?;
        let kin = Kinematics::new(&model);
        let ik = seeded_ik(&model, &StackConfig::default(), scenario.seed);
        let start = IkTarget {
            position_m: nalgebra::Vector3::new(
                0.30,
                0.0,
                calibration_plane_z_m(&scenario.lab()) + 0.15,
            ),
            yaw_rad: None,
        };
        let q = ik
            .solve_global(&start, None)
            .context("no start configuration for the arm above the table")?
            .q;
        let sim = Sim::new(&model, scenario, &SimConfig::default(), &q)?;
        let mut arm = Limited::new(SimArm::new(sim));
        arm.configure()?;
        arm.activate()?;
        let camera = SimCamera::for_scenario(scenario)?;
        let yaw = kin.tool_yaw_rad(&q);
        Ok(Self {
            arm: Some(arm),
            kin,
            ik,
            cfg: ControllerConfig::default(),
            camera,
            scenario: scenario.clone(),
            q,
            yaw,
        })
    }

    fn arm(&self) -> Result<&Limited<SimArm>> {
        self.arm
            .as_ref()
            .context("the arm did not come back from the control thread")
    }

    fn arm_mut(&mut self) -> Result<&mut Limited<SimArm>> {
        self.arm
            .as_mut()
            .context("the arm did not come back from the control thread")
    }

    /// The pusher's position from forward kinematics of the measured joints.
    fn pusher_fk(&mut self) -> Result<[f64; 3]> {
        let mut st = ArmState::default();
        self.arm_mut()?.read(&mut st)?;
        self.q = st.q_rad;
        let p = self.kin.pusher_position(&self.q);
        Ok([p.x, p.y, p.z])
    }

    /// Moves the pusher in a straight line to `to` with the real control stack. `Ok(false)` when
    /// the trajectory check refuses the move.
    fn move_to(&mut self, to: [f64; 3]) -> Result<bool> {
        let from = self.pusher_fk()?;
        let d = ((to[0] - from[0]).powi(2) + (to[1] - from[1]).powi(2) + (to[2] - from[2]).powi(2))
            .sqrt();
        let t = (1.5 * d / CAL_SPEED_M_S).max(0.3);
        let wp = |p: [f64; 3], t_s: f64| CartesianWaypoint {
            x_m: p[0],
            y_m: p[1],
            z_m: p[2],
            yaw_rad: self.yaw,
            t_s,
        };
        let traj = Trajectory::new(1, &[wp(from, 0.0), wp(to, t)])?;
        let checked = match check_trajectory(&self.ik, &self.cfg, traj, &self.q) {
            Ok(c) => c,
            Err(_) => return Ok(false),
        };
        let period_ns = self.arm()?.info().period_ns();
        let runner_cfg = RunnerConfig {
            pacing: Pacing::Lockstep,
            period_ns,
            status_every: 100,
            max_ticks: ((checked.report.duration_s * 3.0 + 10.0) * 1e9 / period_ns as f64) as u64,
            settle_ticks: 500,
        };
        let (cmd_tx, cmd_rx) = crossbeam_channel::bounded(4);
        let (status_tx, status_rx) = crossbeam_channel::bounded(4096);
        cmd_tx
            .try_send(RunnerCommand::Trajectory(checked))
            .context("queueing the trajectory")?;
        cmd_tx
            .try_send(RunnerCommand::StopWhenIdle)
            .context("queueing the stop")?;
        let controller = Controller::new(self.ik.clone(), self.cfg, &self.q);
        // The runner leaves the arm inactive when it stops; a halted arm stays halted.
        if self.arm()?.lifecycle() == slp_hal::Lifecycle::Halted {
            bail!("the arm halted during calibration");
        }
        self.arm_mut()?.activate()?;
        // The arm moves into the control thread for the run and comes back after it.
        let arm = self
            .arm
            .take()
            .context("the arm is already in a control thread")?;
        let clock = arm.inner().sim().clock();
        let handle = Runner::new(arm, clock, controller, runner_cfg).spawn(cmd_rx, status_tx)?;
        while !handle.is_finished() {
            while status_rx.try_recv().is_ok() {}
            std::thread::sleep(std::time::Duration::from_millis(2));
        }
        let (arm, _summary) = match handle.join() {
            Ok(r) => r?,
            Err(_) => bail!("the control thread panicked"),
        };
        self.arm = Some(arm);
        Ok(true)
    }

    fn capture(&mut self, frame: &mut GrayFrame) -> Result<()> {
        let scene = Scene::from_sim(self.arm()?.inner().sim(), &self.scenario);
        self.camera.set_scene(scene);
        self.camera.capture(frame)?;
        Ok(())
    }

    /// Moves to each target, captures, finds the marker; the point pairs and the refused
    /// targets.
    fn measure(&mut self, targets: &[[f64; 3]]) -> Result<(Vec<Correspondence>, Vec<[f64; 3]>)> {
        let mut frame = GrayFrame::default();
        let mut got = Vec::new();
        let mut refused = Vec::new();
        for &t in targets {
            if !self.move_to(t)? {
                refused.push(t);
                continue;
            }
            let world_m = self.pusher_fk()?;
            self.capture(&mut frame)?;
            let img = frame_to_image(&frame)?;
            let image_px = find_marker(&img, &MarkerConfig::default())
                .with_context(|| format!("marker at {world_m:.3?}"))?;
            got.push(Correspondence { world_m, image_px });
        }
        Ok((got, refused))
    }
}

/// The simulator run behind `slp perceive --scenario`: calibrate, capture, identify, compare.
///
/// # Errors
/// When the simulator cannot be built, the arm cannot reach enough calibration points, a
/// marker is not found or a file cannot be written.
pub fn in_simulator(args: &PerceiveArgs, scenario: &Scenario) -> Result<PerceiveReport> {
    let mut rig = Rig::new(scenario)?;
    let plane_z_m = calibration_plane_z_m(&scenario.lab());
    let (fit_t, held_t) = calibration_targets(plane_z_m);
    let (fit, mut refused) = rig.measure(&fit_t)?;
    let (held, refused_held) = rig.measure(&held_t)?;
    refused.extend(refused_held);
    let cal = Calibration::solve(&fit, &held, scenario.camera.resolution)?;
    if let Some(path) = &args.save_calibration {
        std::fs::write(path, cal.to_json())
            .with_context(|| format!("writing {}", path.display()))?;
    }
    // Park the pusher near the base, high up, out of the boxes' way.
    let _ = rig.move_to([0.22, 0.0, plane_z_m + 0.20])?;
    let mut frame = GrayFrame::default();
    rig.capture(&mut frame)?;
    let img = frame_to_image(&frame)?;
    if let Some(path) = &args.save_frame {
        img.save(path)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    let id = identify_image(&img, &IdentifyConfig::default())?;
    let sim = rig.arm()?.inner().sim();
    let truth: Vec<([f64; 3], [f64; 3])> = (0..sim.num_boxes())
        .map(|i| {
            let p = sim.box_pose(i);
            ([p.x_m, p.y_m, p.theta_rad], scenario.boxes[i].size_m)
        })
        .collect();
    let mut report = build_report(&scenario.name, &cal, &id, Some(&truth));
    report.unreachable_points = refused;
    if let Some(path) = &args.image {
        write_overlay(&img, &id, &report, path)?;
    }
    Ok(report)
}

fn load_calibration(cal_path: &Path) -> Result<Calibration> {
    let text = std::fs::read_to_string(cal_path)
        .with_context(|| format!("reading {}", cal_path.display()))?;
    Ok(Calibration::from_json(
        &text,
        &cal_path.display().to_string(),
    )?)
}

fn from_image(args: &PerceiveArgs, img_path: &Path, cal_path: &Path) -> Result<PerceiveReport> {
    let cal = load_calibration(cal_path)?;
    let img = slp_perception::load_image(img_path)?;
    identify_with(
        &mut Identifier::new(),
        &cal,
        &img,
        &img_path.display().to_string(),
        args.image.as_deref(),
    )
}

/// Identifies the boxes of `img` with a saved calibration through `ident` (its buffers kept from
/// frame to frame); writes the overlay to `overlay`.
fn identify_with(
    ident: &mut Identifier,
    cal: &Calibration,
    img: &image::GrayImage,
    source: &str,
    overlay: Option<&Path>,
) -> Result<PerceiveReport> {
    let (w, h) = img.dimensions();
    if [w, h] != cal.resolution {
        return Err(slp_perception::PerceptionError::WrongSize {
            width_px: w,
            height_px: h,
            cal_width_px: cal.resolution[0],
            cal_height_px: cal.resolution[1],
        }
        .into());
    }
    let mut id = Identification::default();
    ident.identify_image_into(img, &IdentifyConfig::default(), &mut id)?;
    let report = build_report(source, cal, &id, None);
    if let Some(path) = overlay {
        write_overlay(img, &id, &report, path)?;
    }
    Ok(report)
}

/// `path` itself for a single frame, else `stem-kkkk.ext`.
fn numbered(path: &Path, k: usize, many: bool) -> PathBuf {
    if !many {
        return path.to_owned();
    }
    let stem = path
        .file_stem()
        .map_or_else(|| "frame".to_owned(), |s| s.to_string_lossy().into_owned());
    let ext = path
        .extension()
        .map_or_else(|| "png".to_owned(), |s| s.to_string_lossy().into_owned());
    path.with_file_name(format!("{stem}-{k:04}.{ext}"))
}

/// Captures `frames` frames from `camera` and identifies the boxes of each with the saved
/// calibration; `source` names frame `k` in its report.
fn from_camera<C>(
    args: &PerceiveArgs,
    camera: &mut C,
    cal: &Calibration,
    frames: usize,
    source: impl Fn(&C, usize) -> String,
) -> Result<Vec<PerceiveReport>>
where
    C: Camera,
    C::Error: std::error::Error + Send + Sync + 'static,
{
    let many = frames > 1;
    let mut frame = GrayFrame::default();
    let mut ident = Identifier::new();
    let mut reports = Vec::with_capacity(frames);
    for k in 0..frames {
        camera
            .capture(&mut frame)
            .with_context(|| format!("capturing frame {k}"))?;
        let name = source(camera, k);
        let img = frame_to_image(&frame)?;
        if let Some(path) = &args.save_frame {
            let path = numbered(path, k, many);
            img.save(&path)
                .with_context(|| format!("writing {}", path.display()))?;
        }
        let overlay = args.image.as_deref().map(|p| numbered(p, k, many));
        reports.push(identify_with(
            &mut ident,
            cal,
            &img,
            &name,
            overlay.as_deref(),
        )?);
    }
    Ok(reports)
}

/// `--camera-folder DIR`: the folder's files in name order.
fn from_folder(args: &PerceiveArgs, dir: &Path, cal_path: &Path) -> Result<Vec<PerceiveReport>> {
    let cal = load_calibration(cal_path)?;
    let mut camera = FolderCamera::open(dir, FolderConfig::default())?;
    let frames = args.frames.map_or(camera.files().len(), |n| n as usize);
    from_camera(args, &mut camera, &cal, frames, |c, k| {
        c.last_file().map_or_else(
            || format!("{} frame {k}", dir.display()),
            |p| p.display().to_string(),
        )
    })
}

/// `--camera /dev/videoN`: a V4L2 device at the calibration's resolution.
#[cfg(feature = "v4l2")]
fn from_v4l2(args: &PerceiveArgs, device: &Path, cal_path: &Path) -> Result<Vec<PerceiveReport>> {
    use slp_perception::cameras::{V4l2Camera, V4l2Config};
    let cal = load_calibration(cal_path)?;
    let cfg = V4l2Config {
        width_px: cal.resolution[0],
        height_px: cal.resolution[1],
        ..V4l2Config::default()
    };
    let mut camera = V4l2Camera::open(device, &cfg)?;
    let frames = args.frames.map_or(1, |n| n as usize);
    from_camera(args, &mut camera, &cal, frames, |c, k| {
        format!(
            "{} ({}) frame {k}",
            device.display(),
            c.layout().format.name()
        )
    })
}

/// `--camera` without the `v4l2` feature: a clear error.
#[cfg(not(feature = "v4l2"))]
fn from_v4l2(_args: &PerceiveArgs, device: &Path, _cal_path: &Path) -> Result<Vec<PerceiveReport>> {
    Err(NoV4l2Build {
        device: device.to_owned(),
    }
    .into())
}

fn build_report(
    source: &str,
    cal: &Calibration,
    id: &Identification,
    truth: Option<&[([f64; 3], [f64; 3])]>,
) -> PerceiveReport {
    let fit_cfg = FitConfig::default();
    let mut boxes = Vec::new();
    let mut used = vec![false; truth.map_or(0, <[_]>::len)];
    for (k, det) in id.detections.iter().enumerate() {
        let plane = rect_to_plane(&det.rect, |uv| cal.image_to_plane(uv));
        let b3: Option<Box3> = cal
            .projective
            .as_ref()
            .and_then(|cam| fit_box(det, cam, &fit_cfg));
        let f = b3.map_or(plane, |b| b.footprint);
        let (x, y, theta, length, breadth) = (
            f.pose.x_m,
            f.pose.y_m,
            f.pose.theta_rad,
            f.length_m,
            f.width_m,
        );
        let mut r = BoxReport {
            id: k,
            x,
            y,
            theta,
            length,
            breadth,
            height: b3.map(|b| b.height_m),
            height_observed: b3.map(|b| b.height_observed),
            image_center_px: det.rect.center_px,
            image_theta: det.rect.theta_rad,
            image_size_px: [det.rect.length_px, det.rect.breadth_px],
            plane,
            truth_index: None,
            error_m: None,
            error_rad: None,
            size_error_m: None,
            height_error_m: None,
            plane_error_m: None,
        };
        if let Some(truth) = truth {
            let nearest = truth
                .iter()
                .enumerate()
                .map(|(i, (p, _))| (i, (p[0] - x).hypot(p[1] - y)))
                .min_by(|a, b| a.1.total_cmp(&b.1));
            if let Some((i, d)) = nearest {
                let (p, s) = truth[i];
                let square = (s[0] - s[1]).abs() < 1e-6;
                let period = if square {
                    std::f64::consts::FRAC_PI_2
                } else {
                    std::f64::consts::PI
                };
                used[i] = true;
                r.truth_index = Some(i);
                r.error_m = Some(d);
                r.error_rad = Some(slp_hal::math::angle_error(theta, p[2], period));
                r.size_error_m = Some((length - s[0]).abs().max((breadth - s[1]).abs()));
                r.height_error_m = r.height.map(|h| h - s[2]);
                r.plane_error_m = Some((p[0] - plane.pose.x_m).hypot(p[1] - plane.pose.y_m));
            }
        }
        boxes.push(r);
    }
    let missed: Vec<usize> = used
        .iter()
        .enumerate()
        .filter(|(_, u)| !**u)
        .map(|(i, _)| i)
        .collect();
    let within_targets = truth.map(|_| {
        missed.is_empty()
            && boxes.iter().all(|b| {
                b.error_m.is_some_and(|e| e <= TARGET_POSITION_M)
                    && b.error_rad.is_some_and(|e| e <= TARGET_ANGLE_RAD)
                    && b.size_error_m.is_some_and(|e| e <= TARGET_SIZE_M)
            })
    });
    PerceiveReport {
        source: source.to_owned(),
        calibration: CalibrationReport {
            map: cal.map.as_str(),
            residual_m: cal.residual_m(),
            affine_corner_error_m: cal.affine_corner_error_m,
            affine_residual_m: cal.affine_residual_m,
            homography_residual_m: cal.homography_residual_m,
            projective_residual_px: cal.projective_residual_px,
            plane_z_m: cal.plane_z_m,
            points: cal.fit_points.len() + cal.held_out.len(),
            held_out: cal.held_out.len(),
            box_model: if cal.projective.is_some() {
                "projective-3d"
            } else {
                cal.map.as_str()
            },
        },
        boxes,
        rejections: id.rejections.clone(),
        missed,
        within_targets,
        unreachable_points: Vec::new(),
    }
}

/// 3 x 5 bitmaps of the digits, one row per 3 bits.
const DIGITS: [[u8; 5]; 10] = [
    [7, 5, 5, 5, 7],
    [2, 6, 2, 2, 7],
    [7, 1, 7, 4, 7],
    [7, 1, 7, 1, 7],
    [5, 5, 7, 1, 1],
    [7, 4, 7, 1, 7],
    [7, 4, 7, 5, 7],
    [7, 1, 1, 1, 1],
    [7, 5, 7, 5, 7],
    [7, 5, 7, 1, 7],
];

fn draw_number(img: &mut image::RgbImage, n: usize, at: (i64, i64), scale: i64, c: image::Rgb<u8>) {
    let text = n.to_string();
    let (w, h) = (i64::from(img.width()), i64::from(img.height()));
    for (k, ch) in text.bytes().enumerate() {
        let d = usize::from(ch - b'0');
        for (row, bits) in DIGITS[d].iter().enumerate() {
            for col in 0..3 {
                if bits & (4 >> col) == 0 {
                    continue;
                }
                for dy in 0..scale {
                    for dx in 0..scale {
                        let x = at.0 + (k as i64 * 4 + col) * scale + dx;
                        let y = at.1 + row as i64 * scale + dy;
                        if x >= 0 && y >= 0 && x < w && y < h {
                            img.put_pixel(x as u32, y as u32, c);
                        }
                    }
                }
            }
        }
    }
}

fn write_overlay(
    img: &image::GrayImage,
    id: &Identification,
    report: &PerceiveReport,
    path: &Path,
) -> Result<()> {
    use imageproc::drawing::draw_line_segment_mut;
    let mut rgb = image::DynamicImage::ImageLuma8(img.clone()).to_rgb8();
    let green = image::Rgb([0u8, 230, 0]);
    let yellow = image::Rgb([255u8, 230, 0]);
    let red = image::Rgb([255u8, 40, 40]);
    let cyan = image::Rgb([0u8, 220, 255]);
    for (det, b) in id.detections.iter().zip(&report.boxes) {
        let c = det.rect.corners();
        for k in 0..4 {
            let p = c[k];
            let q = c[(k + 1) % 4];
            draw_line_segment_mut(
                &mut rgb,
                (p[0] as f32, p[1] as f32),
                (q[0] as f32, q[1] as f32),
                green,
            );
        }
        // The length axis, from the centre.
        let (e1, _) = det.rect.axes();
        let m = det.rect.center_px;
        let a = det.rect.length_px / 2.0;
        draw_line_segment_mut(
            &mut rgb,
            (m[0] as f32, m[1] as f32),
            ((m[0] + a * e1[0]) as f32, (m[1] + a * e1[1]) as f32),
            green,
        );
        // The id at the centre (digits are 3 x 5 cells of 3 px, 4 cells apart).
        let digits = b.id.to_string().len() as i64;
        draw_number(
            &mut rgb,
            b.id,
            (m[0] as i64 - 6 * digits + 2, m[1] as i64 - 7),
            3,
            yellow,
        );
    }
    for r in &id.rejections {
        let (x, y) = (r.center_px[0] as f32, r.center_px[1] as f32);
        draw_line_segment_mut(&mut rgb, (x - 5.0, y - 5.0), (x + 5.0, y + 5.0), red);
        draw_line_segment_mut(&mut rgb, (x - 5.0, y + 5.0), (x + 5.0, y - 5.0), red);
    }
    if let Some(m) = id.marker_px {
        let (x, y) = (m[0] as f32, m[1] as f32);
        draw_line_segment_mut(&mut rgb, (x - 8.0, y), (x + 8.0, y), cyan);
        draw_line_segment_mut(&mut rgb, (x, y - 8.0), (x, y + 8.0), cyan);
    }
    rgb.save(path)
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}
