//! `slp sim serve --can IF [--scenario S]`: the simulated lab as its own process, the rapier
//! world behind the LWA3's M5 protocol on a CAN interface and its camera's frames on iceoryx2
//! (see [`crate::runtime::sim_lab`]). Beside it, the mission runs as on a lab machine:
//! `slp run --backend lwa3 --can IF --camera sim-lab --lab FILE`. Stops on SIGINT or SIGTERM
//! (exit 130 or 143 after the summary) or after `--seconds`; the summary gives the world's
//! truth at the end (`--json`: one JSON object on stdout).

use std::process::ExitCode;

use slp_sim::scenario::Scenario;

use crate::cli::{EXIT_BAD_INPUT, EXIT_FAULT, print_json};
use crate::runtime::ipc::{Names, Shutdown};
use crate::runtime::lab_camera::DEFAULT_LAB_INSTANCE;
use crate::runtime::rig::{CAN_EMULATED, CAN_SIM_LAB};
use crate::runtime::sim_lab::{ServeOptions, ServeSummary, serve};

/// `slp sim ...`.
#[derive(clap::Subcommand, Debug)]
pub(crate) enum SimCommand {
    /// Serve a scenario's world as a lab: its arm as LWA3 modules on a CAN interface (real
    /// time), its overhead camera's frames on iceoryx2 for `slp run --camera sim-lab`.
    Serve(ServeArgs),
}

#[derive(clap::Args, Debug)]
pub(crate) struct ServeArgs {
    /// The CAN interface (e.g. vcan0) the modules answer on.
    #[arg(long)]
    can: String,
    /// A scenario file, or the name of a built-in scenario: the world.
    #[arg(long, default_value = "three-boxes")]
    scenario: String,
    /// Override the scenario's seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Camera frames rendered per second.
    #[arg(long, default_value_t = 15.0)]
    fps: f64,
    /// The modules' watchdog timeout, ms (a host that stalls longer halts them).
    #[arg(long, default_value_t = 100)]
    watchdog_ms: u64,
    /// Stop after this many seconds (default: at SIGINT or SIGTERM).
    #[arg(long)]
    seconds: Option<f64>,
    /// The iceoryx2 instance the camera publishes on (`slp/<instance>/lab/camera`); the
    /// mission's `--camera sim-lab:<instance>` must name the same.
    #[arg(long, default_value = DEFAULT_LAB_INSTANCE)]
    instance: String,
    /// The modules' motor constants (default: the bundled `config/lwa3-motors.toml`); the
    /// driver must convert with the same file to read the right torques.
    #[arg(long, value_name = "FILE", value_parser = crate::cli::can::parse_motors)]
    motors: Option<Box<slp_hal::lwa3::MotorTable>>,
    /// Run the lab at K times real time (0 < K <= 1) on a machine too slow to step its world in
    /// real time (software emulation); the mission beside it takes the same `--time-scale K`.
    #[arg(long, default_value_t = 1.0, value_name = "K")]
    time_scale: f64,
    /// Print the summary as one JSON object on stdout.
    #[arg(long)]
    json: bool,
}

pub(crate) fn run(cmd: &SimCommand) -> ExitCode {
    match cmd {
        SimCommand::Serve(args) => serve_main(args),
    }
}

/// The options of `args`, or why they cannot be used.
fn options(args: &ServeArgs) -> Result<ServeOptions, String> {
    if args.can == CAN_EMULATED || args.can == CAN_SIM_LAB {
        return Err(format!(
            "--can {}: that is the driver's in-process bus; `slp sim serve` needs a CAN interface \
             (e.g. vcan0) that another process's driver opens too",
            args.can
        ));
    }
    if !(args.fps.is_finite() && args.fps > 0.0 && args.fps <= 1000.0) {
        return Err(format!(
            "--fps {}: must be above 0 and at most 1000",
            args.fps
        ));
    }
    if args.watchdog_ms == 0 {
        return Err("--watchdog-ms 0: the watchdog timeout must be at least 1 ms".to_owned());
    }
    if slp_hal::ScaledClock::new(args.time_scale).is_none() {
        return Err(format!(
            "--time-scale {}: must be above 0 and at most 1",
            args.time_scale
        ));
    }
    let duration = match args.seconds {
        None => None,
        Some(s) if s.is_finite() && s > 0.0 => Some(std::time::Duration::from_secs_f64(s)),
        Some(s) => return Err(format!("--seconds {s}: must be a positive number")),
    };
    Ok(ServeOptions {
        seed: args.seed,
        watchdog_ms: args.watchdog_ms,
        fps: args.fps,
        motors: args.motors.as_deref().copied(),
        duration,
        time_scale: args.time_scale,
    })
}

fn serve_main(args: &ServeArgs) -> ExitCode {
    let (opts, scenario, names) = match options(args).and_then(|o| {
        let s = Scenario::resolve(&args.scenario).map_err(|e| e.to_string())?;
        let n = Names::new(&args.instance).map_err(|e| format!("--instance: {e}"))?;
        Ok((o, s, n))
    }) {
        Ok(v) => v,
        Err(e) => {
            eprintln!("slp sim serve: {e}");
            return ExitCode::from(EXIT_BAD_INPUT);
        }
    };
    crate::runtime::ipc::quiet_iceoryx2_logs();
    let _ = crate::runtime::ipc::shutdown::install_signal_handlers();
    #[cfg(target_os = "linux")]
    {
        let bus = match slp_hal::lwa3::socketcan::SocketCanBus::open(&args.can) {
            Ok(b) => b,
            Err(e) => {
                eprintln!("slp sim serve: CAN interface {}: {e}", args.can);
                return ExitCode::from(EXIT_BAD_INPUT);
            }
        };
        crate::runtime::logs::node_log!(
            "sim",
            "serve: {} on {}: LWA3 modules 1..7, the camera on slp/{}/lab/camera at {} \
             frames/s{}; the mission: slp run --backend lwa3 --can {} --camera sim-lab{} --lab FILE{}",
            scenario.name,
            args.can,
            args.instance,
            args.fps,
            if args.time_scale < 1.0 {
                format!(" of the lab's time, at {} times real time", args.time_scale)
            } else {
                String::new()
            },
            args.can,
            if args.instance == DEFAULT_LAB_INSTANCE {
                String::new()
            } else {
                format!(":{}", args.instance)
            },
            if args.time_scale < 1.0 {
                format!(" --time-scale {}", args.time_scale)
            } else {
                String::new()
            }
        );
        let served = match slp_hal::ScaledClock::new(opts.time_scale) {
            Some(clock) if clock.rate() < 1.0 => {
                let mut bus = slp_hal::lwa3::ScaledBus::new(bus, clock);
                serve(&scenario, &mut bus, &names, &opts, &Shutdown::new())
            }
            _ => {
                let mut bus = bus;
                serve(&scenario, &mut bus, &names, &opts, &Shutdown::new())
            }
        };
        match served {
            Ok(summary) => report(&summary, args.json),
            Err(e) => {
                eprintln!("slp sim serve: {e}");
                ExitCode::from(EXIT_FAULT)
            }
        }
    }
    #[cfg(not(target_os = "linux"))]
    {
        let _ = (opts, scenario, names);
        eprintln!("slp sim serve: SocketCAN needs Linux");
        ExitCode::from(EXIT_BAD_INPUT)
    }
}

/// Prints the summary: JSON on stdout, or lines on stderr.
fn report(summary: &ServeSummary, json: bool) -> ExitCode {
    if json {
        if let Err(code) = print_json(summary) {
            return code;
        }
    } else {
        eprintln!(
            "slp sim serve: served {:.1} s, {} CAN frames, {} camera frames ({} failed), the \
             world at most {:.1} ms behind the bus clock",
            summary.served_s,
            summary.frames_handled,
            summary.camera_frames,
            summary.camera_failures,
            summary.max_lag_ms
        );
        for (b, moved) in summary.boxes.iter().zip(&summary.moved_m) {
            eprintln!(
                "  box {}: moved {:.1} mm; {:.1} mm, {:.1} deg from its goal (tilt {:.1} deg)",
                b.id,
                moved * 1e3,
                b.final_error_m * 1e3,
                b.final_error_rad.to_degrees(),
                b.final_tilt_rad.to_degrees()
            );
        }
        eprintln!(
            "  {}",
            if summary.success {
                "every box at its goal"
            } else {
                "not every box at its goal"
            }
        );
    }
    ExitCode::SUCCESS
}
