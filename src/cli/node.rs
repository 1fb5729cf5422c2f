//! `slp node control|planner|perception`: one node of the stack per process, on the same
//! services as `slp run` (`slp/<instance>/...`).

use std::process::ExitCode;
use std::time::Duration;

use serde::Serialize;
use slp_sim::scenario::{LabScenario, Scenario};

use super::{EXIT_BAD_INPUT, EXIT_FAULT, EXIT_NOT_REACHED};
use crate::runtime::ipc::Names;
use crate::runtime::ipc::messages::AfterTrajectory;
use crate::runtime::nodes::mission;
use crate::runtime::nodes::perception::PerceptionOutcome;
use crate::runtime::nodes::planner::PlannerOutcome;
use crate::runtime::nodes::{
    ControlReport, NodeError, NodeOptions, run_backend_control, run_perception_node,
    run_planner_node, set_quiet,
};
use crate::runtime::rig::{BackendSpec, RigOptions};

/// Which node `slp node` runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Backend {
    /// The rapier simulator of the scenario.
    Sim,
    /// The Schunk LWA3 over CAN (`--can IF`; `--can emulated` for the in-process emulator,
    /// `--can sim-lab` for the simulated lab).
    Lwa3,
}

/// Arguments every node takes.
#[derive(clap::Args, Debug, Clone)]
pub struct CommonArgs {
    /// Instance name: the services live under `slp/<instance>/` (two stacks on one host need two
    /// names).
    #[arg(long, default_value = Names::DEFAULT_INSTANCE)]
    pub instance: String,
    /// A scenario file, or the name of a built-in scenario.
    #[arg(long, default_value = "three-boxes")]
    pub scenario: String,
    /// How long to wait for the other nodes, seconds.
    #[arg(long, default_value_t = 30.0)]
    pub peer_timeout_s: f64,
    /// Print one JSON object on stdout when done.
    #[arg(long)]
    pub json: bool,
    /// Override the scenario's seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// The stack's configuration file (as `slp run --config`; give every node the same).
    #[arg(long, value_name = "FILE", value_parser = crate::cli::parse_config)]
    pub config: Option<Box<crate::runtime::config::StackConfig>>,
}

/// What the control node does after the planner's push.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Then {
    /// Stop the control loop once the push is done and the arm has settled.
    Stop,
    /// Keep the loop running, holding position, for the next trajectory.
    Hold,
}

/// `slp node <which>`.
#[derive(clap::Subcommand, Debug, Clone)]
pub enum NodeCommand {
    /// The control loop over a hal::Arm and its services.
    Control {
        /// The arm.
        #[arg(long, value_enum, default_value = "sim")]
        backend: Backend,
        /// With --backend lwa3: the CAN interface, `emulated` (the module emulator alone) or
        /// `sim-lab` (the emulator's joints the simulator's arm, its scene published for
        /// `slp node perception`).
        #[arg(long, default_value = "emulated")]
        can: String,
        /// With --backend lwa3: the modules' motor constants (default: the bundled, unverified
        /// `config/lwa3-motors.toml`).
        #[arg(long, value_name = "FILE", value_parser = crate::cli::can::parse_motors)]
        motors: Option<Box<slp_hal::lwa3::MotorTable>>,
        /// Common arguments.
        #[command(flatten)]
        common: CommonArgs,
        /// Pace the control loop by the wall clock (default: lockstep with the simulator).
        #[arg(long)]
        realtime: bool,
        /// With --realtime: do not ask for SCHED_FIFO, mlockall and core pinning.
        #[arg(long)]
        no_rt: bool,
        /// With --realtime: sleep until this many microseconds before each deadline, then spin.
        #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u64).range(0..=100_000))]
        spin_us: u64,
        /// Lockstep: freeze simulated time whenever the arm has settled, until the next
        /// trajectory (what `slp run` does for the mission).
        #[arg(long)]
        freeze_when_settled: bool,
    },
    /// The planner: the mission with --mission, else the scripted push of `slp track` (the
    /// bring-up of an arm).
    Planner {
        /// Common arguments.
        #[command(flatten)]
        common: CommonArgs,
        /// After the push: stop the control loop, or keep it holding.
        #[arg(long, value_enum, default_value = "stop")]
        then: Then,
        /// Run the whole mission (calibrate, observe, plan, push, learn) instead of the scripted
        /// push; the control node should then run with --freeze-when-settled.
        #[arg(long)]
        mission: bool,
        /// With --mission: the motion model each box is planned and learned with.
        #[arg(long, value_enum, default_value_t = crate::cli::learn::EstimatorArg::Rls)]
        estimator: crate::cli::learn::EstimatorArg,
        /// With --mission: what the mission knows of the table, a lab file (as `slp run --lab`;
        /// give the perception node the same).
        #[arg(long, value_name = "FILE", requires = "mission")]
        lab: Option<std::path::PathBuf>,
    },
    /// The perception node: calibration, identification and tracking of the boxes in the
    /// camera's frames.
    Perception {
        /// Common arguments.
        #[command(flatten)]
        common: CommonArgs,
        /// What perception knows of the table, a lab file (as `slp run --lab`): the boxes are
        /// told apart by matching them to the file's at the first look.
        #[arg(long, value_name = "FILE")]
        lab: Option<std::path::PathBuf>,
        /// On an arm: the overhead camera, a V4L2 capture device (needs a build with
        /// `--features v4l2`) or `sim-lab[:INSTANCE]` (the frames of `slp sim serve`), instead
        /// of the simulated camera; needs --lab.
        #[arg(long, value_name = "DEV|sim-lab", requires = "lab", value_parser = crate::runtime::lab_camera::CameraSpec::parse)]
        camera: Option<crate::runtime::lab_camera::CameraSpec>,
    },
}

/// What one node reports.
#[derive(Debug, Clone, Serialize)]
#[serde(tag = "node", rename_all = "snake_case")]
pub enum NodeReport {
    /// The control node.
    Control(ControlReport),
    /// The planner.
    Planner(PlannerOutcome),
    /// Perception.
    Perception(PerceptionOutcome),
    /// The mission planner.
    Mission(Box<mission::MissionOutcome>),
}

fn options(common: &CommonArgs) -> Result<NodeOptions, String> {
    if !(common.peer_timeout_s.is_finite() && common.peer_timeout_s >= 0.0) {
        return Err(format!(
            "--peer-timeout-s must be >= 0, not {}",
            common.peer_timeout_s
        ));
    }
    Names::new(&common.instance).map_err(|e| e.to_string())?;
    Ok(NodeOptions {
        rig: RigOptions {
            seed: common.seed,
            config: common.config.as_deref().cloned().unwrap_or_default(),
            ..RigOptions::default()
        },
        instance: common.instance.clone(),
        peer_timeout: Duration::from_secs_f64(common.peer_timeout_s),
        ..NodeOptions::default()
    })
}

/// Runs one node in this process until it is done or stopped by SIGINT / SIGTERM.
///
/// # Errors
/// A message for bad input (`Err(Ok(message))`) or the node's failure (`Err(Err(error))`).
pub fn run_node(cmd: &NodeCommand) -> Result<NodeReport, Result<String, NodeError>> {
    let _ = crate::runtime::ipc::shutdown::install_signal_handlers();
    let common = match cmd {
        NodeCommand::Control { common, .. }
        | NodeCommand::Planner { common, .. }
        | NodeCommand::Perception { common, .. } => common,
    };
    let mut opts = options(common).map_err(Ok)?;
    if let NodeCommand::Planner { lab: Some(f), .. }
    | NodeCommand::Perception { lab: Some(f), .. } = cmd
    {
        let lab = LabScenario::load(f).map_err(|e| Ok(format!("--lab: {e}")))?;
        opts.lab = Some(lab);
    }
    let scenario = || Scenario::resolve(&common.scenario).map_err(|e| Ok(e.to_string()));
    match cmd {
        NodeCommand::Control {
            backend,
            can,
            motors,
            realtime,
            no_rt,
            spin_us,
            freeze_when_settled,
            ..
        } => {
            opts.freeze_when_settled = *freeze_when_settled;
            opts.rig.realtime = *realtime;
            opts.rig.request_rt = !no_rt;
            opts.rig.spin_us = *spin_us;
            opts.rig.backend = match backend {
                Backend::Sim if motors.is_some() => {
                    return Err(Ok(crate::cli::can::MOTORS_NEED_LWA3.into()));
                }
                Backend::Sim => BackendSpec::Sim,
                Backend::Lwa3 => BackendSpec::Lwa3 { can: can.clone() },
            };
            opts.rig.motors = motors.as_deref().copied();
            let s = scenario()?;
            run_backend_control(&s, &opts)
                .map(|(r, _)| NodeReport::Control(r))
                .map_err(Err)
        }
        NodeCommand::Planner {
            mission: true,
            estimator,
            ..
        } => {
            let s = scenario()?;
            let names = Names::new(&opts.instance).map_err(|e| Err(e.into()))?;
            let mopts = mission::MissionOptions {
                peer_timeout: opts.peer_timeout,
                exec: opts.rig.config.exec_config(
                    opts.rig.seed.unwrap_or(s.seed),
                    estimator.for_mission().map_err(Ok)?,
                ),
                config: opts.rig.config.clone(),
                progress: true,
                faults: opts.faults.clone(),
            };
            let lab = opts.lab.clone().unwrap_or_else(|| s.lab());
            mission::run_mission(&lab, &names, &opts.shutdown, &mopts)
                .map(|m| NodeReport::Mission(Box::new(m)))
                .map_err(Err)
        }
        NodeCommand::Planner { then, .. } => {
            opts.after = match then {
                Then::Stop => AfterTrajectory::StopWhenIdle,
                Then::Hold => AfterTrajectory::Hold,
            };
            let s = scenario()?;
            run_planner_node(&s, &opts)
                .map(NodeReport::Planner)
                .map_err(Err)
        }
        NodeCommand::Perception {
            camera: Some(camera),
            ..
        } => {
            use crate::runtime::lab_camera::CameraSpec;
            use crate::runtime::nodes::perception::{
                run_device_perception, run_lab_camera_perception,
            };
            if let CameraSpec::Device(device) = camera
                && cfg!(not(feature = "v4l2"))
            {
                return Err(Ok(crate::runtime::nodes::perception::no_v4l2_build(device)));
            }
            let lab = opts
                .lab
                .clone()
                .ok_or_else(|| Ok("--camera needs --lab FILE".to_owned()))?;
            let names = Names::new(&opts.instance).map_err(|e| Err(e.into()))?;
            let stop = &opts.shutdown;
            let seeing =
                crate::runtime::nodes::perception::Seeing::of(&opts.rig.config, opts.peer_timeout);
            match camera {
                CameraSpec::Device(device) => {
                    run_device_perception(&names, stop, device, &lab, seeing)
                }
                CameraSpec::SimLab { instance } => {
                    run_lab_camera_perception(&names, stop, instance, &lab, seeing)
                }
            }
            .map(NodeReport::Perception)
            .map_err(Err)
        }
        NodeCommand::Perception { .. } => {
            let s = scenario()?;
            run_perception_node(&s, &opts)
                .map(NodeReport::Perception)
                .map_err(Err)
        }
    }
}

/// `slp node ...` as the CLI runs it: prints the report (JSON with `--json`, and then no log
/// lines) and maps the outcome to the exit status (0 done, 1 goal not reached, 2 bad input, 3
/// fault).
#[must_use]
pub fn node_main(cmd: &NodeCommand) -> ExitCode {
    let json = match cmd {
        NodeCommand::Control { common, .. }
        | NodeCommand::Planner { common, .. }
        | NodeCommand::Perception { common, .. } => common.json,
    };
    if json {
        // The report on stdout is the output; the log lines would be noise beside it.
        set_quiet(true);
    }
    match run_node(cmd) {
        Ok(report) => {
            if json {
                if let Err(code) = crate::cli::print_json(&report) {
                    return code;
                }
            } else {
                println!("{report:#?}");
            }
            match &report {
                NodeReport::Control(r) if r.fault.is_some() => ExitCode::from(EXIT_FAULT),
                NodeReport::Control(r) if r.trajectories_done == 0 => {
                    ExitCode::from(EXIT_NOT_REACHED)
                }
                NodeReport::Planner(p) if !p.done => ExitCode::from(EXIT_NOT_REACHED),
                NodeReport::Mission(m) => ExitCode::from(crate::cli::mission_exit_code(
                    &m.exec.reason,
                    m.exec.success,
                    false,
                )),
                _ => ExitCode::SUCCESS,
            }
        }
        Err(Ok(bad)) => {
            eprintln!("slp: {bad}");
            ExitCode::from(EXIT_BAD_INPUT)
        }
        Err(Err(e)) => {
            eprintln!("slp: {e}");
            ExitCode::from(EXIT_FAULT)
        }
    }
}
