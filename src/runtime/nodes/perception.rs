//! The perception node: answers [`PerceptionRequestMsg`]s with the [`Pipeline`] of
//! `slp-perception` over frames from any [`slp_hal::Camera`] (generic: [`run_perception_with`]).
//! The camera's clock must be the requester's: `not_before_ns` is compared with frame stamps.
//!
//! - `Observe`: a frame exposed no earlier than `not_before_ns`, identified, placed in the world
//!   and tracked (boxes that touch split with the sizes of [`PerceptionSetup::sizes`], see
//!   [`slp_perception::split`]); the boxes (ids: the scenario's or the lab file's order, see
//!   [`slp_perception::pipeline`]) go out
//!   as an [`ObjectListMsg`] with `request_seq` = the request's `seq` on `objects`, then an ack
//!   with `value` = the number of boxes seen. Fewer than a non-zero `expected`: the list still
//!   goes out, the ack says `BOX_MISSING`. Knowing a lab file ([`PerceptionSetup::knowing`]),
//!   the first frame with boxes matches them to the file's; a mismatch is `NO_MATCH`, the log
//!   line saying which boxes and why.
//! - `Marker`: a frame, the pusher's marker found in it and kept with `point_m` for the
//!   calibration; the ack carries the marker's image point.
//! - `Calibrate`: the calibration solved from the pairs kept so far, the last `held_out` held
//!   out; the ack's `value` is the held-out residual, metres.
//!
//! Every request gets exactly one [`PerceptionAckMsg`] on `perception/ack`; a failure is an ack
//! with a [`perception_code`] and a log line, never a panic or a silent drop. Codes:
//! `UNKNOWN_REQUEST` (kind), `NOT_CALIBRATED` (observing first), `NO_FRAME` (nothing new enough
//! within [`PerceptionSetup::frame_timeout`]: camera errors of kind `Timeout`, or of kind
//! `Configuration`, no usable camera), `BAD_FRAME` (any other camera error, or the image
//! pipeline failed), `NO_MARKER`, `CALIBRATION_FAILED` (also a non-finite `point_m`),
//! `BOX_MISSING`, `NO_MATCH`.
//!
//! Every frame captured is also published on `camera/frame` ([`FrameHeaderMsg`] header, `[u8]`
//! pixels; `seq` counts the frames, `stamp_ns` is the one of the object list made from it) so
//! another node can save pictures.
//!
//! In the simulator the frames come from [`SimSceneCamera`]: it renders the newest
//! [`SimSceneMsg`] the control node publishes (the simulator's box poses and pusher; box sizes
//! from the scenario) with the scenario's simulated camera. Perception itself never sees more
//! than the rendered image. Camera faults (`--fault camera-*`) wrap it in a
//! [`FaultyCamera`]. On an arm they come from a V4L2 device ([`run_device_perception`]).

use std::time::{Duration, Instant};

use iceoryx2::node::Node;
use slp_hal::{Camera, CameraInfo, Error as _, ErrorKind, GrayFrame, TimestampNs};
use slp_perception::identify::frame_to_image;
use slp_perception::{
    Calibration, FileBox, MatchConfig, PerceivedBox, PerceptionError, Pipeline, PipelineConfig,
};
use slp_sim::scenario::{LabScenario, Scenario};
use slp_sim::{Scene, SimCamera};

use super::NodeError;
use crate::runtime::faults::{FaultSpec, FaultyCamera};
use crate::runtime::ipc::events::{Inlet, Outlet};
use crate::runtime::ipc::frames::FrameOutlet;
use crate::runtime::ipc::messages::{
    MAX_OBJECTS, ObjectListMsg, PerceptionAckMsg, PerceptionRequestKind, PerceptionRequestMsg,
    SimSceneMsg, TrackedBox, perception_code,
};
use crate::runtime::ipc::topics;
use crate::runtime::ipc::{Names, Shutdown, Svc, create_node};
use crate::runtime::lab_camera::LabCamera;
use crate::runtime::logs::node_log;

/// The node's longest sleep on a listener when nothing is published (it wakes on the
/// requester's and the scene publisher's notifications; the timeout is for shutdowns and
/// frame timeouts).
const WAIT_SLICE: Duration = Duration::from_millis(20);
/// The longest single wait on the camera, so a shutdown is seen while waiting.
const FRAME_SLICE: Duration = Duration::from_millis(50);

/// The pause before asking again a camera that answered Timeout without waiting.
const IMMEDIATE_RETRY: Duration = Duration::from_millis(2);

/// Why a [`SimSceneCamera`] gave no frame.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SimSceneCameraError {
    /// Nothing exposed at or after `not_before_ns` arrived in time.
    #[error(
        "no frame exposed at or after {not_before_ns} ns within {waited_ms} ms (newest: {newest_ns:?} ns)"
    )]
    Timeout {
        /// The earliest exposure asked for, ns.
        not_before_ns: u64,
        /// How long it waited, ms.
        waited_ms: u64,
        /// The newest exposure the camera had, ns.
        newest_ns: Option<u64>,
    },
    /// Receiving a scene from the `sim/scene` topic failed.
    #[error("scene camera: receiving a scene: {message}")]
    Receive {
        /// iceoryx2's message.
        message: String,
    },
    /// A scene holds a value the renderer cannot draw.
    #[error("scene camera: scene at {stamp_ns} ns: {what}")]
    BadScene {
        /// The scene's stamp, ns.
        stamp_ns: u64,
        /// What is wrong with it.
        what: String,
    },
    /// The simulated camera failed to render.
    #[error("scene camera: {error}")]
    Render {
        /// Its error.
        error: slp_sim::camera::SimCameraError,
    },
}

impl slp_hal::Error for SimSceneCameraError {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::Timeout { .. } => ErrorKind::Timeout,
            Self::Receive { .. } | Self::BadScene { .. } => ErrorKind::Communication,
            Self::Render { error } => error.kind(),
        }
    }
}

/// The simulated camera over the `sim/scene` topic: renders the newest [`SimSceneMsg`] with the
/// scenario's [`SimCamera`]. Its clock is the simulator's (the scenes' stamps).
pub struct SimSceneCamera {
    // Keeps the subscriber's node alive.
    _node: Node<Svc>,
    scenes: Inlet<SimSceneMsg>,
    newest: Option<SimSceneMsg>,
    camera: SimCamera,
    scenario: Scenario,
    received: u64,
}

impl std::fmt::Debug for SimSceneCamera {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimSceneCamera")
            .field("scenario", &self.scenario.name)
            .field("newest_ns", &self.newest.map(|m| m.stamp_ns))
            .field("received", &self.received)
            .finish_non_exhaustive()
    }
}

impl SimSceneCamera {
    /// Subscribes to the scenes of `names` (its own iceoryx2 node, `slp-perception-camera-...`)
    /// and builds the camera of `scenario`.
    ///
    /// # Errors
    /// [`NodeError`] when the service or the camera cannot be set up.
    pub fn new(names: &Names, scenario: &Scenario) -> Result<Self, NodeError> {
        let node = create_node(names, "perception-camera")?;
        let topic = topics::SIM_SCENE;
        let scenes = Inlet::<SimSceneMsg>::create(&node, names, topic, None)?;
        let camera = SimCamera::for_scenario(scenario).map_err(|e| NodeError::Setup {
            message: format!("the simulated camera of {}: {e}", scenario.name),
        })?;
        Ok(Self {
            _node: node,
            scenes,
            newest: None,
            camera,
            scenario: scenario.clone(),
            received: 0,
        })
    }

    /// Stamp of the newest scene received, ns.
    #[must_use]
    pub fn newest_stamp_ns(&self) -> Option<u64> {
        self.newest.map(|m| m.stamp_ns)
    }

    /// Scenes received so far.
    #[must_use]
    pub fn scenes_received(&self) -> u64 {
        self.received
    }

    fn drain(&mut self) -> Result<(), SimSceneCameraError> {
        loop {
            match self.scenes.receive() {
                Ok(Some(s)) => {
                    self.newest = Some(*s.payload());
                    self.received += 1;
                }
                Ok(None) => return Ok(()),
                Err(e) => {
                    return Err(SimSceneCameraError::Receive {
                        message: format!("{e:?}"),
                    });
                }
            }
        }
    }

    /// Renders scene `m` into `frame`.
    fn render(
        &mut self,
        m: &SimSceneMsg,
        frame: &mut GrayFrame,
    ) -> Result<(), SimSceneCameraError> {
        let scene = scene_of(m, &self.scenario)?;
        self.camera.set_scene(scene);
        self.camera
            .capture(frame)
            .map_err(|error| SimSceneCameraError::Render { error })
    }
}

/// The camera's scene of `m` ([`SimSceneMsg::to_scene`]) after checking that every value it
/// uses is finite (a renderer fed NaN draws nonsense).
fn scene_of(m: &SimSceneMsg, scenario: &Scenario) -> Result<Scene, SimSceneCameraError> {
    let n = usize::try_from(m.count)
        .unwrap_or(usize::MAX)
        .min(MAX_OBJECTS)
        .min(scenario.boxes.len());
    let bad = |what: String| SimSceneCameraError::BadScene {
        stamp_ns: m.stamp_ns,
        what,
    };
    if let Some((i, b)) = m
        .boxes
        .iter()
        .take(n)
        .enumerate()
        .find(|(_, b)| !b.iter().all(|v| v.is_finite()))
    {
        return Err(bad(format!("box {i} is not finite: {b:?}")));
    }
    if m.has_pusher != 0
        && !(m.pusher_m.iter().all(|v| v.is_finite())
            && m.pusher_radius_m.is_finite()
            && m.pusher_radius_m > 0.0)
    {
        return Err(bad(format!(
            "the pusher is not usable: {:?}, radius {}",
            m.pusher_m, m.pusher_radius_m
        )));
    }
    Ok(m.to_scene(scenario))
}

impl Camera for SimSceneCamera {
    type Error = SimSceneCameraError;

    fn info(&self) -> CameraInfo {
        self.camera.info()
    }

    /// Renders the newest scene received so far.
    ///
    /// # Errors
    /// [`SimSceneCameraError::Timeout`] (waiting 0 ms) before the first scene;
    /// [`SimSceneCameraError::Receive`] or [`SimSceneCameraError::BadScene`] for a scene that
    /// cannot be had or drawn.
    fn capture(&mut self, frame: &mut GrayFrame) -> Result<(), Self::Error> {
        self.capture_after(0, Duration::ZERO, frame)
    }

    /// Renders the newest scene once one stamped at or after `not_before_ns` has been received,
    /// waking on the control node's notifications, waiting at most `timeout`.
    ///
    /// # Errors
    /// [`SimSceneCameraError::Timeout`] when none arrives in time; as
    /// [`SimSceneCamera::capture`] otherwise.
    fn capture_after(
        &mut self,
        not_before_ns: TimestampNs,
        timeout: Duration,
        frame: &mut GrayFrame,
    ) -> Result<(), Self::Error> {
        let start = Instant::now();
        loop {
            self.drain()?;
            if let Some(m) = self.newest.filter(|m| m.stamp_ns >= not_before_ns) {
                return self.render(&m, frame);
            }
            let elapsed = start.elapsed();
            if elapsed >= timeout {
                return Err(SimSceneCameraError::Timeout {
                    not_before_ns,
                    waited_ms: u64::try_from(elapsed.as_millis()).unwrap_or(u64::MAX),
                    newest_ns: self.newest_stamp_ns(),
                });
            }
            // Woken by the control node's notification after each new scene.
            self.scenes.wait((timeout - elapsed).min(WAIT_SLICE));
        }
    }
}

/// What the perception node runs with.
#[derive(Debug, Clone)]
pub struct PerceptionSetup<C> {
    /// Where frames come from; its clock is the requester's.
    pub camera: C,
    /// The rough world `(x, y)` of each box, metres: box `i` is reported with id `i` (in the
    /// simulator: the scenario's start positions).
    pub labels: Vec<[f64; 2]>,
    /// Each box's `[length, width, height]`, metres, where known (in the simulator: the
    /// scenario's sizes): the split of touching boxes fits these ([`Pipeline::set_sizes`]).
    pub sizes: Vec<Option<[f64; 3]>>,
    /// Identification, marker search, 3D fit, tracking and labelling settings.
    pub pipeline: PipelineConfig,
    /// A saved calibration to start with (`None`: calibrate with `Marker` and `Calibrate`
    /// requests first).
    pub calibration: Option<Calibration>,
    /// How long a request waits for a frame exposed no earlier than its `not_before_ns` (the
    /// camera is this node's peer).
    pub frame_timeout: Duration,
    /// Publish every captured frame on `camera/frame`.
    pub publish_frames: bool,
    /// Height reported for a box placed by a plane map (which measures none), metres.
    pub unmeasured_height_m: f64,
    /// The lab file's boxes, to be matched at the first look ([`Pipeline::match_at_first_look`])
    /// instead of labelled by `labels` (then empty); see [`Self::knowing`].
    pub file_boxes: Option<Vec<FileBox>>,
}

impl<C> PerceptionSetup<C> {
    /// A setup with the default pipeline settings, no saved calibration, frames published.
    #[must_use]
    pub fn new(camera: C, labels: Vec<[f64; 2]>, frame_timeout: Duration) -> Self {
        let pipeline = PipelineConfig::default();
        Self {
            camera,
            labels,
            sizes: Vec::new(),
            pipeline,
            calibration: None,
            frame_timeout,
            publish_frames: true,
            unmeasured_height_m: pipeline.fit.height_prior_m,
            file_boxes: None,
        }
    }

    /// The same setup with the pipeline's settings `pipeline` (the height of a box a plane map
    /// places is its fit's prior).
    #[must_use]
    pub fn with_pipeline(mut self, pipeline: PipelineConfig) -> Self {
        self.unmeasured_height_m = pipeline.fit.height_prior_m;
        self.pipeline = pipeline;
        self
    }

    /// The same setup for a table known as `lab` tells it: the boxes labelled by matching them
    /// to the file's at the first look (by size, and by start where the file gives one), the
    /// sizes the file's.
    #[must_use]
    pub fn knowing(mut self, lab: &LabScenario) -> Self {
        self.labels = Vec::new();
        self.sizes = lab.boxes.iter().map(|b| Some(b.size_m)).collect();
        self.file_boxes = Some(
            lab.boxes
                .iter()
                .map(|b| FileBox {
                    size_m: b.size_m,
                    start_m: b.start.map(|p| [p.x_m, p.y_m]),
                })
                .collect(),
        );
        self
    }
}

impl PerceptionSetup<SimSceneCamera> {
    /// The simulator's setup: the camera of `scenario` over the scenes of `names`, labels at the
    /// scenario's start positions, sizes the scenario's.
    ///
    /// # Errors
    /// As [`SimSceneCamera::new`].
    pub fn sim(
        names: &Names,
        scenario: &Scenario,
        frame_timeout: Duration,
    ) -> Result<Self, NodeError> {
        let labels = scenario
            .boxes
            .iter()
            .map(|b| [b.start.x_m, b.start.y_m])
            .collect();
        let mut setup = Self::new(SimSceneCamera::new(names, scenario)?, labels, frame_timeout);
        setup.sizes = scenario.boxes.iter().map(|b| Some(b.size_m)).collect();
        Ok(setup)
    }
}

/// What the perception node did.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct PerceptionOutcome {
    /// Requests received.
    pub requests: u64,
    /// `Observe` requests.
    pub observe: u64,
    /// `Marker` requests.
    pub marker: u64,
    /// `Calibrate` requests.
    pub calibrate: u64,
    /// Requests of an unknown kind.
    pub unknown: u64,
    /// Requests answered with a failure (any code).
    pub failures: u64,
    /// Frames captured (rendered, in the simulator).
    pub frames: u64,
    /// Frames published on `camera/frame`.
    pub frames_published: u64,
    /// Acks, object lists or frames that could not be sent.
    pub send_failures: u64,
    /// The last calibration's held-out residual, metres.
    pub calibration_residual_m: Option<f64>,
    /// Calibration point pairs kept.
    pub calibration_points: usize,
    /// Mean wall time of an answered `Observe` from receipt to ack (frame wait included), ms.
    pub mean_observe_ms: Option<f64>,
    /// The boxes of the last successful `Observe`.
    pub last_boxes: Vec<PerceivedBox>,
}

/// How a perception node waits for frames and what it looks for in them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Seeing {
    /// How long a request waits for a frame (the node's peer timeout).
    pub frame_timeout: Duration,
    /// The pipeline's settings (`[perception]` of the stack's configuration).
    pub pipeline: PipelineConfig,
}

impl Seeing {
    /// The stack's `config` with `frame_timeout`.
    #[must_use]
    pub fn of(config: &crate::runtime::config::StackConfig, frame_timeout: Duration) -> Self {
        Self {
            frame_timeout,
            pipeline: config.pipeline_config(),
        }
    }
}

/// The simulator's perception node: [`PerceptionSetup::sim`] then [`run_perception_with`].
///
/// # Errors
/// As both.
pub fn run_sim_perception(
    names: &Names,
    shutdown: &Shutdown,
    scenario: &Scenario,
    frame_timeout: Duration,
) -> Result<PerceptionOutcome, NodeError> {
    let setup = PerceptionSetup::sim(names, scenario, frame_timeout)?;
    run_perception_with(names, shutdown, setup)
}

/// [`run_sim_perception`] with the camera faults among `faults` applied to every frame
/// ([`FaultyCamera`], noise seeded by `seed`; without camera faults the same), knowing the table
/// as `lab` tells it where one is given ([`PerceptionSetup::knowing`]).
///
/// # Errors
/// As [`run_sim_perception`].
pub fn run_sim_perception_with_faults(
    names: &Names,
    shutdown: &Shutdown,
    scenario: &Scenario,
    lab: Option<&LabScenario>,
    seeing: Seeing,
    faults: &[FaultSpec],
    seed: u64,
) -> Result<PerceptionOutcome, NodeError> {
    let mut setup =
        PerceptionSetup::sim(names, scenario, seeing.frame_timeout)?.with_pipeline(seeing.pipeline);
    if let Some(lab) = lab {
        setup = setup.knowing(lab);
    }
    if !faults.iter().any(FaultSpec::is_camera) {
        return run_perception_with(names, shutdown, setup);
    }
    let faulty = setup.map_camera(|camera| FaultyCamera::new(camera, faults, seed));
    run_perception_with(names, shutdown, faulty)
}

/// The lab's perception node: frames from the V4L2 capture device `device` (at the lab file's
/// camera resolution, or the nearest the driver has), the boxes matched to `lab`'s at the first
/// look ([`PerceptionSetup::knowing`]). The frames' stamps are `CLOCK_MONOTONIC`, the clock of
/// the real arm's control node.
///
/// # Errors
/// [`NodeError::Setup`] when the device does not open, or when this binary was built without
/// the `v4l2` feature; else as [`run_perception_with`].
pub fn run_device_perception(
    names: &Names,
    shutdown: &Shutdown,
    device: &std::path::Path,
    lab: &LabScenario,
    seeing: Seeing,
) -> Result<PerceptionOutcome, NodeError> {
    #[cfg(feature = "v4l2")]
    {
        use slp_perception::cameras::{V4l2Camera, V4l2Config};
        let cfg = V4l2Config {
            width_px: lab.camera.resolution[0],
            height_px: lab.camera.resolution[1],
            ..V4l2Config::default()
        };
        let camera = V4l2Camera::open(device, &cfg).map_err(|e| NodeError::Setup {
            message: format!("camera {}: {e}", device.display()),
        })?;
        let setup = PerceptionSetup::new(camera, Vec::new(), seeing.frame_timeout)
            .with_pipeline(seeing.pipeline)
            .knowing(lab);
        run_perception_with(names, shutdown, setup)
    }
    #[cfg(not(feature = "v4l2"))]
    {
        let _ = (names, shutdown, lab, seeing);
        Err(NodeError::Setup {
            message: no_v4l2_build(device),
        })
    }
}

/// The perception node of a mission beside `slp sim serve`: frames from the simulated lab's
/// camera on iceoryx2 instance `lab_instance` ([`LabCamera`], stamps on `CLOCK_MONOTONIC` like
/// a V4L2 camera's), at the lab file's camera resolution, the boxes matched to `lab`'s at the
/// first look.
///
/// # Errors
/// [`NodeError::Setup`] for a bad instance name or a camera service that cannot be had; else as
/// [`run_perception_with`].
pub fn run_lab_camera_perception(
    names: &Names,
    shutdown: &Shutdown,
    lab_instance: &str,
    lab: &LabScenario,
    seeing: Seeing,
) -> Result<PerceptionOutcome, NodeError> {
    let setup_err = |e: &dyn std::fmt::Display| NodeError::Setup {
        message: format!("the simulated lab's camera (slp/{lab_instance}/lab/camera): {e}"),
    };
    let lab_names = Names::new(lab_instance).map_err(|e| setup_err(&e))?;
    let info = CameraInfo {
        width_px: lab.camera.resolution[0],
        height_px: lab.camera.resolution[1],
    };
    let camera = LabCamera::connect(&lab_names, info).map_err(|e| setup_err(&e))?;
    let setup = PerceptionSetup::new(camera, Vec::new(), seeing.frame_timeout)
        .with_pipeline(seeing.pipeline)
        .knowing(lab);
    run_perception_with(names, shutdown, setup)
}

/// Why `--camera DEV` cannot be used by a binary built without the `v4l2` feature.
#[must_use]
pub fn no_v4l2_build(device: &std::path::Path) -> String {
    format!(
        "`--camera {}`: this slp was built without V4L2 support; rebuild it with \
         `cargo build --release --features v4l2` (which needs libclang, Debian: libclang-dev)",
        device.display()
    )
}

impl<C> PerceptionSetup<C> {
    /// The same setup with its camera replaced by `wrap(camera)` (a fault injector, say).
    #[must_use]
    pub fn map_camera<D>(self, wrap: impl FnOnce(C) -> D) -> PerceptionSetup<D> {
        let Self {
            camera,
            labels,
            sizes,
            pipeline,
            calibration,
            frame_timeout,
            publish_frames,
            unmeasured_height_m,
            file_boxes,
        } = self;
        PerceptionSetup {
            camera: wrap(camera),
            labels,
            sizes,
            pipeline,
            calibration,
            frame_timeout,
            publish_frames,
            unmeasured_height_m,
            file_boxes,
        }
    }
}

struct Server<C> {
    camera: C,
    /// The frame buffer every capture reuses.
    frame: GrayFrame,
    pipeline: Pipeline,
    frame_timeout: Duration,
    unmeasured_height_m: f64,
    objects: Outlet<ObjectListMsg>,
    acks: Outlet<PerceptionAckMsg>,
    frames: Option<FrameOutlet>,
    shutdown: Shutdown,
    outcome: PerceptionOutcome,
    observe_ms_sum: f64,
    observe_answered: u64,
}

/// A failed request: its code and the log line.
type Failure = (u32, String);

/// Runs the perception node over `setup.camera` until `shutdown`.
///
/// # Errors
/// [`NodeError`] when the services cannot be set up. A failed request is an ack, not an error.
pub fn run_perception_with<C: Camera>(
    names: &Names,
    shutdown: &Shutdown,
    setup: PerceptionSetup<C>,
) -> Result<PerceptionOutcome, NodeError> {
    let node = create_node(names, "perception")?;
    let rq = topics::PERCEPTION_REQUEST;
    let requests = Inlet::<PerceptionRequestMsg>::create(&node, names, rq, None)?;
    let objects = Outlet::<ObjectListMsg>::create(&node, names, topics::OBJECTS)?;
    let acks = Outlet::<PerceptionAckMsg>::create(&node, names, topics::PERCEPTION_ACK)?;
    let frames = if setup.publish_frames {
        match FrameOutlet::create(&node, names, topics::CAMERA_FRAME) {
            Ok(p) => Some(p),
            Err(e) => {
                node_log!(
                    "perception",
                    "frames will not be published on {}: {e}",
                    names.path(topics::CAMERA_FRAME),
                );
                None
            }
        }
    } else {
        None
    };
    let mut pipeline = match &setup.file_boxes {
        Some(file) => {
            Pipeline::match_at_first_look(file.clone(), MatchConfig::default(), setup.pipeline)
        }
        None => Pipeline::new(setup.labels.clone(), setup.pipeline),
    };
    pipeline.set_sizes(setup.sizes.clone());
    let calibrated = setup.calibration.is_some();
    if let Some(c) = setup.calibration {
        pipeline.set_calibration(c);
    }
    node_log!(
        "perception",
        "up on slp/{}: {}, {}",
        names.instance(),
        match &setup.file_boxes {
            Some(file) => format!("{} boxes to match at the first look", file.len()),
            None => format!("{} labelled boxes", setup.labels.len()),
        },
        if calibrated {
            "calibrated from a saved calibration"
        } else {
            "waiting for marker and calibrate requests"
        },
    );
    let mut server = Server {
        camera: setup.camera,
        frame: GrayFrame::default(),
        pipeline,
        frame_timeout: setup.frame_timeout,
        unmeasured_height_m: setup.unmeasured_height_m,
        objects,
        acks,
        frames,
        shutdown: shutdown.clone(),
        outcome: PerceptionOutcome::default(),
        observe_ms_sum: 0.0,
        observe_answered: 0,
    };
    let mut receive_errors = 0u64;
    while !shutdown.is_requested() {
        match requests.receive() {
            Ok(Some(sample)) => {
                let r = *sample.payload();
                drop(sample);
                server.handle(&r);
            }
            Ok(None) => {
                requests.wait(WAIT_SLICE);
            }
            Err(e) => {
                receive_errors += 1;
                if receive_errors.is_power_of_two() {
                    node_log!(
                        "perception",
                        "receiving a request failed ({receive_errors} so far): {e:?}",
                    );
                }
                requests.wait(WAIT_SLICE);
            }
        }
    }
    let mut outcome = server.outcome;
    outcome.calibration_points = server.pipeline.markers().len();
    outcome.mean_observe_ms = (server.observe_answered > 0)
        .then(|| server.observe_ms_sum / server.observe_answered as f64);
    Ok(outcome)
}

impl<C: Camera> Server<C> {
    fn handle(&mut self, r: &PerceptionRequestMsg) {
        let start = Instant::now();
        self.outcome.requests += 1;
        let mut ack = PerceptionAckMsg {
            seq: r.seq,
            ok: 1,
            ..PerceptionAckMsg::default()
        };
        let result = match r.request_kind() {
            Some(PerceptionRequestKind::Observe) => {
                self.outcome.observe += 1;
                self.observe(r, &mut ack)
            }
            Some(PerceptionRequestKind::Marker) => {
                self.outcome.marker += 1;
                self.marker(r, &mut ack)
            }
            Some(PerceptionRequestKind::Calibrate) => {
                self.outcome.calibrate += 1;
                self.calibrate(r, &mut ack)
            }
            None => {
                self.outcome.unknown += 1;
                Err((
                    perception_code::UNKNOWN_REQUEST,
                    format!("unknown kind {}", r.kind),
                ))
            }
        };
        if let Err((code, why)) = result {
            self.outcome.failures += 1;
            ack.ok = 0;
            ack.code = code;
            node_log!(
                "perception",
                "request {} failed ({}): {why}",
                r.seq,
                perception_code::describe(code),
            );
        }
        if !self.acks.send(ack) {
            self.outcome.send_failures += 1;
            node_log!("perception", "cannot send the ack of request {}", r.seq,);
        }
        if r.request_kind() == Some(PerceptionRequestKind::Observe) && ack.frame_stamp_ns != 0 {
            self.observe_answered += 1;
            self.observe_ms_sum += start.elapsed().as_secs_f64() * 1e3;
        }
    }

    /// Captures into `self.frame` a frame exposed at or after `not_before_ns`, in slices so a
    /// shutdown is seen; published on `camera/frame` when enabled.
    fn frame(&mut self, not_before_ns: u64) -> Result<(), Failure> {
        let start = Instant::now();
        let deadline = start + self.frame_timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let asked = left.min(FRAME_SLICE);
            let called = Instant::now();
            let Err(e) = self
                .camera
                .capture_after(not_before_ns, asked, &mut self.frame)
            else {
                break;
            };
            match e.kind() {
                ErrorKind::Timeout => {
                    // A camera that answers Timeout without waiting (a dropped frame, a
                    // snapshot older than asked) is asked again after a pause, not in a spin.
                    let spent = called.elapsed();
                    if spent < asked / 2 {
                        std::thread::sleep((asked - spent).min(IMMEDIATE_RETRY));
                    }
                    if left.is_zero() || self.shutdown.is_requested() {
                        let waited_ms =
                            u64::try_from(start.elapsed().as_millis()).unwrap_or(u64::MAX);
                        return Err((
                            perception_code::NO_FRAME,
                            format!(
                                "no frame exposed at or after {not_before_ns} ns within \
                                 {waited_ms} ms (last: {e})"
                            ),
                        ));
                    }
                }
                ErrorKind::Configuration => {
                    return Err((perception_code::NO_FRAME, e.to_string()));
                }
                _ => return Err((perception_code::BAD_FRAME, e.to_string())),
            }
        }
        self.outcome.frames += 1;
        let frame = &self.frame;
        if let Some(outlet) = &self.frames {
            let seq = self.outcome.frames;
            match outlet.send(frame, seq) {
                Ok(()) => self.outcome.frames_published += 1,
                Err(e) => {
                    self.outcome.send_failures += 1;
                    node_log!("perception", "cannot publish frame {seq}: {e}");
                }
            }
        }
        Ok(())
    }

    fn observe(
        &mut self,
        r: &PerceptionRequestMsg,
        ack: &mut PerceptionAckMsg,
    ) -> Result<(), Failure> {
        if self.pipeline.calibration().is_none() {
            return Err((
                perception_code::NOT_CALIBRATED,
                "no calibration yet: send marker and calibrate requests first".to_owned(),
            ));
        }
        self.frame(r.not_before_ns)?;
        let stamp_ns = self.frame.stamp_ns;
        ack.frame_stamp_ns = stamp_ns;
        let image = frame_to_image(&self.frame).map_err(bad_frame)?;
        let seen = self.pipeline.observe(&image, stamp_ns).map_err(bad_frame)?;
        let mut boxes: Vec<TrackedBox> = seen
            .boxes
            .iter()
            .map(|b| TrackedBox {
                id: u32::try_from(b.id).unwrap_or(u32::MAX),
                pose: b.footprint.pose,
                size_m: [
                    b.footprint.length_m,
                    b.footprint.width_m,
                    b.height_m.unwrap_or(self.unmeasured_height_m),
                ],
                stamp_ns,
            })
            .collect();
        if boxes.len() > MAX_OBJECTS {
            node_log!(
                "perception",
                "request {}: {} boxes, the list carries the first {MAX_OBJECTS}",
                r.seq,
                boxes.len(),
            );
            boxes.truncate(MAX_OBJECTS);
        }
        if !seen.unlabelled.is_empty() {
            node_log!(
                "perception",
                "request {}: {} box(es) fit no label and are left out of the list",
                r.seq,
                seen.unlabelled.len(),
            );
        }
        // `boxes` fits by construction; an empty list if it somehow did not.
        let list = ObjectListMsg::new(stamp_ns, r.seq, &boxes).unwrap_or_default();
        if !self.objects.send(list) {
            self.outcome.send_failures += 1;
            node_log!(
                "perception",
                "cannot send the object list of request {}",
                r.seq,
            );
        }
        ack.value = boxes.len() as f64;
        self.outcome.last_boxes = seen.boxes;
        let expected = usize::try_from(r.expected).unwrap_or(usize::MAX);
        if expected > 0 && boxes.len() < expected {
            let ids: Vec<u32> = boxes.iter().map(|b| b.id).collect();
            return Err((
                perception_code::BOX_MISSING,
                format!(
                    "{} of {expected} boxes seen (ids {ids:?}) in the frame at {stamp_ns} ns",
                    boxes.len(),
                ),
            ));
        }
        Ok(())
    }

    fn marker(
        &mut self,
        r: &PerceptionRequestMsg,
        ack: &mut PerceptionAckMsg,
    ) -> Result<(), Failure> {
        self.frame(r.not_before_ns)?;
        ack.frame_stamp_ns = self.frame.stamp_ns;
        let image = frame_to_image(&self.frame).map_err(bad_frame)?;
        match self.pipeline.add_marker(&image, r.point_m) {
            Ok(px) => {
                ack.image_px = px;
                Ok(())
            }
            Err(e @ PerceptionError::MarkerNotFound { .. }) => {
                Err((perception_code::NO_MARKER, e.to_string()))
            }
            Err(e @ PerceptionError::NotFinite { .. }) => Err((
                perception_code::CALIBRATION_FAILED,
                format!("point {:?}: {e}", r.point_m),
            )),
            Err(e) => Err(bad_frame(e)),
        }
    }

    fn calibrate(
        &mut self,
        r: &PerceptionRequestMsg,
        ack: &mut PerceptionAckMsg,
    ) -> Result<(), Failure> {
        let n = self.pipeline.markers().len();
        let resolution = self.pipeline.marker_resolution().unwrap_or([0, 0]);
        let held = usize::try_from(r.held_out).unwrap_or(usize::MAX);
        let residual = self.pipeline.calibrate(held, resolution).map_err(|e| {
            (
                perception_code::CALIBRATION_FAILED,
                format!("{n} pairs, {held} held out: {e}"),
            )
        })?;
        ack.value = residual;
        self.outcome.calibration_residual_m = Some(residual);
        let projective = self
            .pipeline
            .calibration()
            .and_then(|c| c.projective_residual_px);
        node_log!(
            "perception",
            "calibrated from {n} pairs ({held} held out): held-out residual {:.2} mm{}",
            residual * 1e3,
            projective.map_or_else(String::new, |p| format!(", projective camera {p:.3} px")),
        );
        Ok(())
    }
}

fn bad_frame(e: PerceptionError) -> Failure {
    let code = match e {
        PerceptionError::NoMatch(_) => perception_code::NO_MATCH,
        _ => perception_code::BAD_FRAME,
    };
    (code, e.to_string())
}
