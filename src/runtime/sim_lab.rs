//! The simulated lab as a process of its own (`slp sim serve --can IF`): the rapier world of a
//! scenario behind the LWA3's M5 protocol on a CAN bus, on the wall clock, with its overhead
//! camera rendering frames for another process. The mission then runs as it would in a lab:
//! `slp run --backend lwa3 --can IF --camera sim-lab --lab FILE`, the LWA3 driver on the bus,
//! the frames through [`crate::runtime::lab_camera::LabCamera`], and nothing of the world but
//! what the lab file says.
//!
//! Three threads:
//! - `slp-lab-world`: steps the world one physics step at a time (the simulator's period) to the
//!   lab's clock and sleeps when it is there, as a real arm moves whether or not it is asked;
//! - the caller's: receives each CAN frame and answers at once from the modules as the world
//!   last left them (a frame meets the modules at most one physics step after it arrived: the
//!   lab's answers wait for a step, never for the world to catch up; the world holds its next
//!   step for a moment after an answer, so a driver's cycle of requests is answered through);
//! - `slp-lab-camera`: at the camera's rate, renders the newest view of the world (published by
//!   the plant after every physics step) with the scenario's simulated camera and publishes it
//!   on `slp/<instance>/lab/camera`, stamped with the view's time.
//!
//! The lab's clock is [`ScaledClock`] at [`ServeOptions::time_scale`] (`CLOCK_MONOTONIC` at 1);
//! the bus must be on the same clock ([`slp_hal::lwa3::ScaledBus`] below 1). The world keeps up
//! only if the machine steps it faster than that clock runs; the summary's `max_lag_ms` says
//! how far it fell behind.

use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use serde::Serialize;
use slp_hal::lwa3::{Bus, BusError, Emulator, EmulatorConfig, JointPlant, MotorTable};
use slp_hal::{Camera, Clock, GrayFrame, ScaledClock};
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
    /// A time scale outside (0, 1].
    #[error("time scale {0}: must be above 0 and at most 1")]
    TimeScale(f64),
    /// A thread of the lab panicked while it held the world.
    #[error("a thread of the lab panicked while it held the world")]
    Poisoned,
}

/// The world the lab's threads share: the module emulator over the rapier world, and whether a
/// frame is waiting for an answer.
struct World {
    emulator: Mutex<Emulator<LabPlant>>,
    answering: AtomicBool,
    /// When the last frame was answered, `CLOCK_MONOTONIC` ns.
    answered_ns: AtomicU64,
}

/// How long after an answer the world waits before its next step, of the lab's time: the next
/// request of the driver's cycle comes at once, and a step between two of them would make each
/// wait for it (the world catches up once the cycle is through).
const ANSWER_HOLD_NS: u64 = 300_000;

/// Steps the world one physics step at a time to `clock`'s time until `stop`, sleeping when it
/// is there; the longest it fell behind, ns of `clock`.
fn step_world(world: &World, clock: ScaledClock, stop: &AtomicBool) -> u64 {
    let mut max_lag = 0u64;
    while !stop.load(Ordering::Relaxed) {
        // A frame waiting for an answer goes first (a mutex is not fair: a world catching up
        // would take it back step after step).
        while world.answering.load(Ordering::Acquire) {
            std::thread::yield_now();
        }
        let hold_until = world
            .answered_ns
            .load(Ordering::Acquire)
            .saturating_add(clock.to_wall_duration_ns(ANSWER_HOLD_NS));
        let wall = slp_hal::MonotonicClock::read_ns();
        if wall < hold_until {
            std::thread::sleep(Duration::from_nanos(hold_until - wall));
            continue;
        }
        let emulator = &world.emulator;
        let now = clock.now_ns();
        let Ok(mut e) = emulator.lock() else {
            return max_lag;
        };
        let t = e.now_ns();
        let period = e.plant().period_ns().max(1);
        if t < now {
            e.advance_to((t + period).min(now));
            max_lag = max_lag.max(now.saturating_sub(t + period));
            continue;
        }
        drop(e);
        // There: sleep to the next step's time.
        let wake = clock.to_wall_ns(t + period);
        let wall = slp_hal::MonotonicClock::read_ns();
        if wake > wall {
            std::thread::sleep(Duration::from_nanos(wake - wall));
        }
    }
    max_lag
}

/// Answers each frame `bus` receives from the modules as the world last left them, until
/// `stop`.
fn answer_frames<B: Bus>(world: &World, bus: &mut B, stop: &AtomicBool) -> Result<(), ServeError> {
    let mut pending = [slp_hal::lwa3::codec::Frame::default(); 2];
    while !stop.load(Ordering::Relaxed) {
        let Some(f) = bus.receive(1_000_000)? else {
            continue;
        };
        let mut n = 0usize;
        world.answering.store(true, Ordering::Release);
        let locked = world.emulator.lock();
        if let Ok(mut e) = locked {
            let at = e.now_ns();
            e.handle(at, &f, &mut |_, r| {
                if n < pending.len() {
                    pending[n] = *r;
                    n += 1;
                }
            });
        }
        world
            .answered_ns
            .store(slp_hal::MonotonicClock::read_ns(), Ordering::Release);
        world.answering.store(false, Ordering::Release);
        if n == 0 && world.emulator.is_poisoned() {
            return Err(ServeError::Poisoned);
        }
        for r in &pending[..n] {
            bus.send(r)?;
        }
    }
    Ok(())
}

/// Serves `scenario`'s world on `bus` (e.g. a SocketCAN interface; on the clock of
/// `opts.time_scale`, see the module docs) and its camera on iceoryx2 instance `names` until
/// `shutdown` or `opts.duration`; then the world's truth.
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
    // The world's arm starts where a default stack would put it: the plant knows nothing of the
    // stack's configuration.
    let robot = Robot::for_scenario(
        scenario,
        &crate::runtime::config::StackConfig::default(),
        opts.seed,
    )?;
    let sim = world(scenario, &robot, &[])?;
    let motors = match opts.motors {
        Some(m) => m,
        None => MotorTable::bundled().map_err(|e| ServeError::Motors(e.to_string()))?,
    };
    let clock = ScaledClock::new(opts.time_scale).ok_or(ServeError::TimeScale(opts.time_scale))?;
    let t0 = clock.now_ns();
    let (tap, reader) = slp_sim::scene_tap();
    let plant = LabPlant::new(sim).with_tap(tap, scenario, t0);
    let mut cfg = EmulatorConfig::lwa3(&robot.model.limits, &robot.q_home);
    cfg.watchdog_timeout_ns = opts.watchdog_ms.saturating_mul(1_000_000);
    let emulator = Emulator::with_plant(cfg, t0, plant, Some(motors));
    let camera =
        SimCamera::for_scenario(scenario).map_err(|e| ServeError::Camera(e.to_string()))?;
    let node = create_node(names, "lab")?;
    let outlet = FrameOutlet::create(&node, names, topics::LAB_CAMERA)?;

    let world = World {
        emulator: Mutex::new(emulator),
        answering: AtomicBool::new(false),
        answered_ns: AtomicU64::new(0),
    };
    let stop = AtomicBool::new(false);
    let started = Instant::now();
    let (camera_frames, camera_failures, served, max_lag_ns) = std::thread::scope(|s| {
        let cam = std::thread::Builder::new()
            .name("slp-lab-camera".into())
            .spawn_scoped(s, || {
                let fps = opts.fps * opts.time_scale;
                publish_frames(scenario, camera, &reader, &outlet, fps, &stop)
            });
        let stepper = std::thread::Builder::new()
            .name("slp-lab-world".into())
            .spawn_scoped(s, || step_world(&world, clock, &stop));
        let watch = s.spawn(|| {
            while !stop.load(Ordering::Relaxed) {
                if shutdown.is_requested() || opts.duration.is_some_and(|d| started.elapsed() >= d)
                {
                    stop.store(true, Ordering::Relaxed);
                }
                std::thread::sleep(Duration::from_millis(20));
            }
        });
        let served = answer_frames(&world, bus, &stop);
        stop.store(true, Ordering::Relaxed);
        let _ = watch.join();
        let lag = match stepper {
            Ok(h) => h.join().unwrap_or(0),
            Err(_) => 0,
        };
        let (frames, failures) = match cam {
            Ok(h) => h.join().unwrap_or((0, 0)),
            Err(_) => (0, 0),
        };
        (frames, failures, served, lag)
    });
    match served {
        // An in-process wire whose other end was dropped: the driver is done.
        Ok(()) | Err(ServeError::Bus(BusError::Disconnected)) => {}
        Err(e) => return Err(e),
    }
    let emulator = world
        .emulator
        .into_inner()
        .map_err(|_| ServeError::Poisoned)?;
    let frames_handled = emulator.frames_handled();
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
        max_lag_ms: clock.to_wall_duration_ns(max_lag_ns) as f64 * 1e-6,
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
