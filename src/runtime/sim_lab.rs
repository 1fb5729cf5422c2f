//! The simulated lab as a process of its own (`slp sim serve --can IF`): the rapier world of a
//! scenario behind the LWA3's M5 protocol on a CAN bus, on the wall clock, with its overhead
//! camera rendering frames for another process. The mission then runs as it would in a lab:
//! `slp run --backend lwa3 --can IF --camera sim-lab --lab FILE`, the LWA3 driver on the bus,
//! the frames through [`crate::runtime::lab_camera::LabCamera`], and nothing of the world but
//! what the lab file says.
//!
//! Two threads:
//! - the caller's: the module emulator ([`Emulator::serve`]) receives each frame, advances the
//!   world to the bus clock (`CLOCK_MONOTONIC`; the physics in steps of the simulator's period)
//!   and answers at once;
//! - `slp-lab-camera`: at the camera's rate, renders the newest view of the world (published by
//!   the plant after every physics step) with the scenario's simulated camera and publishes it
//!   on `slp/<instance>/lab/camera`, stamped with the view's time.
//!
//! The world runs in real time only if the machine can step it faster than real time; when it
//! falls behind, the modules answer late (the driver sees ack timeouts) and the summary's
//! `max_lag_ms` says by how much.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use serde::Serialize;
use slp_hal::lwa3::{Bus, BusError, Emulator, EmulatorConfig, MotorTable};
use slp_hal::{Camera, GrayFrame};
use slp_sim::scenario::Scenario;
use slp_sim::{LabPlant, SceneReader, SimCamera};

use crate::runtime::ipc::frames::FrameOutlet;
use crate::runtime::ipc::messages::SimSceneMsg;
use crate::runtime::ipc::{IpcError, Names, Shutdown, create_node, topics};
use crate::runtime::rig::{RigError, Robot, world};
use crate::runtime::run::{TruthBox, truth_boxes};

/// What `slp sim serve` is told.
#[derive(Debug, Clone)]
pub struct ServeOptions {
    /// Overrides the scenario's seed (the IK's, for the home pose).
    pub seed: Option<u64>,
    /// The modules' watchdog timeout, ms.
    pub watchdog_ms: u64,
    /// Frames rendered per second.
    pub fps: f64,
    /// The modules' motor constants (the currents they report); `None`: the bundled ones, as
    /// the driver assumes.
    pub motors: Option<MotorTable>,
    /// Stop after this long (`None`: until SIGINT or SIGTERM), real time.
    pub duration: Option<Duration>,
    /// The lab's time against real time (1; less for a slowed lab, whose bus the caller puts on
    /// the same [`slp_hal::ScaledClock`]): the camera renders `fps` frames a second of it.
    pub time_scale: f64,
}

impl Default for ServeOptions {
    /// The seed of the scenario, a 100 ms watchdog, 15 frames a second, the bundled motors, no
    /// time limit.
    fn default() -> Self {
        Self {
            seed: None,
            watchdog_ms: 100,
            fps: 15.0,
            motors: None,
            duration: None,
            time_scale: 1.0,
        }
    }
}

/// What a served lab did, with the world's truth at the end.
#[derive(Debug, Clone, Serialize)]
pub struct ServeSummary {
    /// The scenario.
    pub scenario: String,
    /// CAN frames the modules received.
    pub frames_handled: u64,
    /// Camera frames published.
    pub camera_frames: u64,
    /// Camera frames that could not be rendered or published.
    pub camera_failures: u64,
    /// How long it served, s.
    pub served_s: f64,
    /// The largest lag of the world behind the bus clock after a frame was handled, ms.
    pub max_lag_ms: f64,
    /// Each box at the end, against its goal.
    pub boxes: Vec<TruthBox>,
    /// How far each box's centre moved from its start, m.
    pub moved_m: Vec<f64>,
    /// Every box within the scenario's goal tolerance at the end.
    pub success: bool,
}

/// Why a lab could not be served.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ServeError {
    /// The world could not be built.
    #[error(transparent)]
    Rig(#[from] RigError),
    /// The camera's service could not be had.
    #[error("the lab camera: {0}")]
    Ipc(#[from] IpcError),
    /// The scenario's camera cannot be simulated.
    #[error("the lab camera: {0}")]
    Camera(String),
    /// The motor constants could not be had.
    #[error("motor constants: {0}")]
    Motors(String),
    /// The bus failed.
    #[error("CAN bus: {0}")]
    Bus(#[from] BusError),
}

/// Serves `scenario`'s world on `bus` (e.g. a SocketCAN interface) and its camera on iceoryx2
/// instance `names` until `shutdown` or `opts.duration`; then the world's truth.
///
/// # Errors
/// [`ServeError`]: a scenario the simulator refuses, a camera service that cannot be had, a bus
/// error.
pub fn serve<B: Bus>(
    scenario: &Scenario,
    bus: &mut B,
    names: &Names,
    opts: &ServeOptions,
    shutdown: &Shutdown,
) -> Result<ServeSummary, ServeError> {
    let robot = Robot::for_scenario(scenario, opts.seed)?;
    let sim = world(scenario, &robot, &[])?;
    let motors = match opts.motors {
        Some(m) => m,
        None => MotorTable::bundled().map_err(|e| ServeError::Motors(e.to_string()))?,
    };
    let t0 = bus.now_ns();
    let (tap, reader) = slp_sim::scene_tap();
    let plant = LabPlant::new(sim).with_tap(tap, scenario, t0);
    let mut cfg = EmulatorConfig::lwa3(&robot.model.limits, &robot.q_home);
    cfg.watchdog_timeout_ns = opts.watchdog_ms.saturating_mul(1_000_000);
    let mut emulator = Emulator::with_plant(cfg, t0, plant, Some(motors));
    let camera =
        SimCamera::for_scenario(scenario).map_err(|e| ServeError::Camera(e.to_string()))?;
    let node = create_node(names, "lab")?;
    let outlet = FrameOutlet::create(&node, names, topics::LAB_CAMERA)?;

    let stop = AtomicBool::new(false);
    let started = Instant::now();
    let (camera_frames, camera_failures, served) = std::thread::scope(|s| {
        let cam = std::thread::Builder::new()
            .name("slp-lab-camera".into())
            .spawn_scoped(s, || {
                let fps = opts.fps * opts.time_scale;
                publish_frames(scenario, camera, &reader, &outlet, fps, &stop)
            });
        let watch = s.spawn(|| {
            while !stop.load(Ordering::Relaxed) {
                if shutdown.is_requested() || opts.duration.is_some_and(|d| started.elapsed() >= d)
                {
                    stop.store(true, Ordering::Relaxed);
                }
                std::thread::sleep(Duration::from_millis(20));
            }
        });
        let served = emulator.serve(bus, &stop);
        stop.store(true, Ordering::Relaxed);
        let _ = watch.join();
        let (frames, failures) = match cam {
            Ok(h) => h.join().unwrap_or((0, 0)),
            Err(_) => (0, 0),
        };
        (frames, failures, served)
    });
    match served {
        // An in-process wire whose other end was dropped: the driver is done.
        Ok(()) | Err(BusError::Disconnected) => {}
        Err(e) => return Err(e.into()),
    }
    let frames_handled = emulator.frames_handled();
    let emulator_lag_ns = emulator.max_serve_lag_ns();
    let sim = emulator.into_plant().into_sim();
    let poses = sim.box_poses();
    let tilts: Vec<f64> = (0..sim.num_boxes()).map(|i| sim.box_tilt_rad(i)).collect();
    let (boxes, success) = truth_boxes(scenario, &poses, Some(&tilts));
    let moved_m = scenario
        .boxes
        .iter()
        .zip(&poses)
        .map(|(b, p)| (p.x_m - b.start.x_m).hypot(p.y_m - b.start.y_m))
        .collect();
    Ok(ServeSummary {
        scenario: scenario.name.clone(),
        frames_handled,
        camera_frames,
        camera_failures,
        served_s: started.elapsed().as_secs_f64(),
        max_lag_ms: emulator_lag_ns as f64 * 1e-6,
        boxes,
        moved_m,
        success,
    })
}

/// Renders the newest view of the world `fps` times a second (real time) and publishes it until
/// `stop`; the frames published and the ones that failed.
fn publish_frames(
    scenario: &Scenario,
    mut camera: SimCamera,
    reader: &SceneReader,
    outlet: &FrameOutlet,
    fps: f64,
    stop: &AtomicBool,
) -> (u64, u64) {
    let period = Duration::from_secs_f64(1.0 / fps.clamp(0.01, 1000.0));
    let mut frame = GrayFrame::default();
    let (mut sent, mut failed, mut last_stamp) = (0u64, 0u64, None);
    let mut next = Instant::now();
    while !stop.load(Ordering::Relaxed) {
        next += period;
        if let Some(tap) = reader.read()
            && last_stamp != Some(tap.stamp_ns)
        {
            last_stamp = Some(tap.stamp_ns);
            camera.set_scene(SimSceneMsg::from_tap(&tap).to_scene(scenario));
            match camera.capture(&mut frame) {
                // Stamped with the view's time on the bus clock, as a camera stamps its exposure.
                Ok(()) => match outlet.send(&frame, sent) {
                    Ok(()) => sent += 1,
                    Err(_) => failed += 1,
                },
                Err(_) => failed += 1,
            }
        }
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        } else {
            next = now;
        }
    }
    (sent, failed)
}
