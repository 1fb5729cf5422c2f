//! The `hal::Camera` conformance suite (`tests/common/camera_conformance.rs`) stamped out for
//! every camera: the simulator's `SimCamera`, the perception node's `SimSceneCamera` over real
//! iceoryx2, the `LabCamera` over the frames `slp sim serve` publishes (real iceoryx2), the
//! `FolderCamera` over a folder of rendered frames, the `FaultyCamera` wrapper, and the
//! `V4l2Camera`, which reports itself skipped (ignored) where it cannot run.
//! Also: a dropped frame of the fault wrapper is a `Timeout` the next request gets past.
#![allow(missing_docs, clippy::unwrap_used)]

use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use iceoryx2::port::publisher::Publisher;
use slp::runtime::faults::{FaultSpec, FaultyCamera, FaultyCameraError};
use slp::runtime::ipc::frames::FrameOutlet;
use slp::runtime::ipc::messages::SimSceneMsg;
use slp::runtime::ipc::topics;
use slp::runtime::ipc::{Names, Svc, create_node, open_topic};
use slp::runtime::lab_camera::LabCamera;
use slp::runtime::nodes::perception::SimSceneCamera;
use slp_hal::{Camera, Error, ErrorKind, GrayFrame};
use slp_perception::cameras::{AtEnd, FolderCamera, FolderConfig};
use slp_sim::SimCamera;
use slp_sim::camera::Renderer;
use slp_sim::scenario::Scenario;

mod common;

use common::camera_conformance::{CameraClock, CameraRig};

fn scenario() -> Scenario {
    Scenario::builtin("three-boxes").unwrap()
}

/// The simulator's camera, handed a scene per exposure.
struct SimRig(SimCamera, Scenario);

impl CameraRig for SimRig {
    type Camera = SimCamera;
    const CLOCK: CameraClock = CameraClock::External;
    fn camera(&mut self) -> &mut SimCamera {
        &mut self.0
    }
    fn expose(&mut self, stamp_ns: u64) {
        self.0
            .set_scene(common::camera::start_scene(&self.1, stamp_ns));
    }
}

fn sim_rig() -> SimRig {
    let s = scenario();
    SimRig(SimCamera::for_scenario(&s).unwrap(), s)
}

/// A camera with noise and occlusions over the simulator's (drops break no contract but make
/// every check retry; they have their own test below).
struct FaultyRig(FaultyCamera<SimCamera>, Scenario);

impl CameraRig for FaultyRig {
    type Camera = FaultyCamera<SimCamera>;
    const CLOCK: CameraClock = CameraClock::External;
    fn camera(&mut self) -> &mut Self::Camera {
        &mut self.0
    }
    fn expose(&mut self, stamp_ns: u64) {
        self.0
            .inner_mut()
            .set_scene(common::camera::start_scene(&self.1, stamp_ns));
    }
}

fn faulty_rig() -> FaultyRig {
    let s = scenario();
    let faults = [
        FaultSpec::CameraNoise { sigma: 12.0 },
        FaultSpec::CameraOcclude { every: 2 },
    ];
    FaultyRig(
        FaultyCamera::new(SimCamera::for_scenario(&s).unwrap(), &faults, 3),
        s,
    )
}

/// The perception node's camera: scenes published on `sim/scene` as the control node does.
struct SceneRig {
    camera: SimSceneCamera,
    s: Scenario,
    scenes: Publisher<Svc, SimSceneMsg, ()>,
    _node: iceoryx2::node::Node<Svc>,
}

impl CameraRig for SceneRig {
    type Camera = SimSceneCamera;
    const CLOCK: CameraClock = CameraClock::External;
    fn camera(&mut self) -> &mut SimSceneCamera {
        &mut self.camera
    }
    fn expose(&mut self, stamp_ns: u64) {
        let mut m = SimSceneMsg {
            stamp_ns,
            count: u32::try_from(self.s.boxes.len()).unwrap(),
            ..SimSceneMsg::default()
        };
        for (dst, b) in m.boxes.iter_mut().zip(&self.s.boxes) {
            *dst = [b.start.x_m, b.start.y_m, b.start.theta_rad, 0.0];
        }
        self.scenes.send_copy(m).unwrap();
    }
}

/// A name of its own for each rig of this process (folders, iceoryx2 instances).
fn unique(what: &str) -> String {
    static N: AtomicU64 = AtomicU64::new(0);
    format!(
        "t{}-{what}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    )
}

fn scene_rig() -> SceneRig {
    let s = scenario();
    let names = Names::new(&unique("camconf")).unwrap();
    let node = create_node(&names, "test").unwrap();
    let camera = SimSceneCamera::new(&names, &s).unwrap();
    let scenes = open_topic::<SimSceneMsg>(&node, &names, topics::SIM_SCENE)
        .unwrap()
        .publisher_builder()
        .create()
        .unwrap();
    SceneRig {
        camera,
        s,
        scenes,
        _node: node,
    }
}

/// A folder of three rendered frames, looping (the folder removed with the rig).
struct FolderRig(FolderCamera, #[allow(dead_code)] TempDir);

impl CameraRig for FolderRig {
    type Camera = FolderCamera;
    const CLOCK: CameraClock = CameraClock::Virtual;
    fn camera(&mut self) -> &mut FolderCamera {
        &mut self.0
    }
    fn expose(&mut self, _: u64) {}
}

struct TempDir(PathBuf);

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Writes `n` frames of the scenario's camera, rendered from its start scene, as PNG files.
fn rendered_folder(n: usize) -> TempDir {
    let dir = std::env::temp_dir().join(format!("slp-{}", unique("camconf")));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let s = scenario();
    let mut r = Renderer::new(&s.camera, &s.table, s.seed).unwrap();
    let mut f = GrayFrame::default();
    for k in 0..n {
        r.render(&common::camera::start_scene(&s, 0), &mut f);
        image::GrayImage::from_raw(f.width_px, f.height_px, f.pixels.clone())
            .unwrap()
            .save(dir.join(format!("frame-{k:03}.png")))
            .unwrap();
    }
    TempDir(dir)
}

fn folder_rig() -> FolderRig {
    let dir = rendered_folder(3);
    let cfg = FolderConfig {
        at_end: AtEnd::Loop,
        ..FolderConfig::default()
    };
    FolderRig(FolderCamera::open(&dir.0, cfg).unwrap(), dir)
}

camera_conformance!(sim_camera, sim_rig());
camera_conformance!(faulty_sim_camera, faulty_rig());
camera_conformance!(sim_scene_camera, scene_rig());
camera_conformance!(folder_camera, folder_rig());
camera_conformance!(lab_camera, lab_rig());

/// The mission's camera beside `slp sim serve`: frames rendered here and published on
/// `lab/camera` as the server does.
struct LabRig {
    camera: LabCamera,
    renderer: SimCamera,
    s: Scenario,
    frames: FrameOutlet,
    sent: u64,
    _node: iceoryx2::node::Node<Svc>,
}

impl CameraRig for LabRig {
    type Camera = LabCamera;
    const CLOCK: CameraClock = CameraClock::External;
    fn camera(&mut self) -> &mut LabCamera {
        &mut self.camera
    }
    fn expose(&mut self, stamp_ns: u64) {
        self.renderer
            .set_scene(common::camera::start_scene(&self.s, stamp_ns));
        let mut f = GrayFrame::default();
        self.renderer.capture(&mut f).unwrap();
        self.frames.send(&f, self.sent).unwrap();
        self.sent += 1;
    }
}

fn lab_rig() -> LabRig {
    let s = scenario();
    let names = Names::new(&unique("labcam")).unwrap();
    let node = create_node(&names, "test").unwrap();
    let renderer = SimCamera::for_scenario(&s).unwrap();
    let camera = LabCamera::connect(&names, renderer.info()).unwrap();
    let frames = FrameOutlet::create(&node, &names, topics::LAB_CAMERA).unwrap();
    LabRig {
        camera,
        renderer,
        s,
        frames,
        sent: 0,
        _node: node,
    }
}

/// Frames of another size than the lab file's camera are refused, named with both sizes, as
/// bad configuration (asking again will not help).
#[test]
fn a_lab_camera_refuses_frames_of_another_resolution() {
    let mut rig = lab_rig();
    let want = rig.camera.info();
    let names = Names::new(&unique("labcam-size")).unwrap();
    let node = create_node(&names, "test").unwrap();
    let frames = FrameOutlet::create(&node, &names, topics::LAB_CAMERA).unwrap();
    let mut camera = LabCamera::connect(
        &names,
        slp_hal::CameraInfo {
            width_px: want.width_px / 2,
            height_px: want.height_px,
        },
    )
    .unwrap();
    rig.renderer
        .set_scene(common::camera::start_scene(&rig.s, 5));
    let mut f = GrayFrame::default();
    rig.renderer.capture(&mut f).unwrap();
    frames.send(&f, 0).unwrap();
    let e = camera
        .capture_after(0, Duration::from_secs(5), &mut f)
        .unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Configuration, "{e}");
    let msg = e.to_string();
    assert!(
        msg.contains(&format!("{} x {}", want.width_px, want.height_px))
            && msg.contains(&format!("{} x {}", want.width_px / 2, want.height_px)),
        "{msg}"
    );
}

/// `camera-drop`: the dropped frame is an error of kind `Timeout` (so the perception node waits
/// on), and the next request gets a frame.
#[test]
fn a_dropped_frame_is_a_timeout_and_the_next_request_gets_a_frame() {
    let s = scenario();
    let mut cam = FaultyCamera::new(
        SimCamera::for_scenario(&s).unwrap(),
        &[FaultSpec::CameraDrop { every: 2 }],
        1,
    );
    cam.inner_mut()
        .set_scene(common::camera::start_scene(&s, 10));
    let mut f = GrayFrame::default();
    cam.capture_after(10, Duration::from_secs(1), &mut f)
        .unwrap();
    let e = cam
        .capture_after(10, Duration::from_secs(1), &mut f)
        .unwrap_err();
    assert!(
        matches!(
            e,
            FaultyCameraError::Dropped {
                frame: 2,
                stamp_ns: 10
            }
        ),
        "{e}"
    );
    assert_eq!(e.kind(), ErrorKind::Timeout);
    cam.capture_after(10, Duration::from_secs(1), &mut f)
        .unwrap();
    assert_eq!(f.stamp_ns, 10);
    assert_eq!(cam.injected, [1, 0, 0]);
    // The wrapped camera's own errors pass through with their kind.
    let e = cam.capture_after(11, Duration::ZERO, &mut f).unwrap_err();
    assert!(matches!(e, FaultyCameraError::Camera { .. }), "{e}");
    assert_eq!(e.kind(), ErrorKind::Timeout);
}

/// The V4L2 camera on `SLP_V4L2_DEVICE` (default `/dev/video0`), every check ignored so that it
/// is reported as skipped, not passed: this machine has no capture device. Where one exists (the
/// kernel's `vivid` loaded), `cargo test --features v4l2 --test camera_conformance -- --ignored`
/// runs it; without a device that run fails, saying so.
#[cfg(feature = "v4l2")]
mod v4l2 {
    use super::*;
    use slp_hal::{Clock, MonotonicClock};
    use slp_perception::cameras::{V4l2Camera, V4l2Config};

    struct V4l2Rig(V4l2Camera, u64);

    impl CameraRig for V4l2Rig {
        type Camera = V4l2Camera;
        const CLOCK: CameraClock = CameraClock::External;
        fn camera(&mut self) -> &mut V4l2Camera {
            &mut self.0
        }
        /// The device exposes frames at its own rate on `CLOCK_MONOTONIC`: wait until then.
        fn expose(&mut self, stamp_ns: u64) {
            let now = MonotonicClock.now_ns();
            std::thread::sleep(Duration::from_nanos(stamp_ns.saturating_sub(now)));
        }
        fn origin_ns(&self) -> u64 {
            self.1
        }
        fn clock_now_ns(&self) -> Option<u64> {
            Some(MonotonicClock.now_ns())
        }
    }

    fn rig() -> V4l2Rig {
        let dev = std::env::var_os("SLP_V4L2_DEVICE")
            .map_or_else(|| PathBuf::from("/dev/video0"), PathBuf::from);
        assert!(
            dev.exists(),
            "skipped: no V4L2 capture device at {} (load vivid or set SLP_V4L2_DEVICE)",
            dev.display()
        );
        let cam = V4l2Camera::open(&dev, &V4l2Config::default()).unwrap();
        eprintln!("{}: {:?}", dev.display(), cam.layout());
        V4l2Rig(cam, MonotonicClock.now_ns())
    }

    #[test]
    #[ignore = "skipped: needs a V4L2 capture device (none here; vivid is not loaded)"]
    fn frames_match_info() {
        common::camera_conformance::frames_match_info(rig());
    }
    #[test]
    #[ignore = "skipped: needs a V4L2 capture device (none here; vivid is not loaded)"]
    fn stamps_are_at_or_after_the_asked_and_never_go_back() {
        common::camera_conformance::stamps_are_at_or_after_the_asked_and_never_go_back(rig());
    }
    #[test]
    #[ignore = "skipped: needs a V4L2 capture device (none here; vivid is not loaded)"]
    fn the_future_is_a_timeout_not_a_hang() {
        common::camera_conformance::the_future_is_a_timeout_not_a_hang(rig());
    }
    #[test]
    #[ignore = "skipped: needs a V4L2 capture device (none here; vivid is not loaded)"]
    fn the_buffer_is_reused() {
        common::camera_conformance::the_buffer_is_reused(rig());
    }

    /// The perception node asks in 50 ms slices; a device that delivers a frame less often than
    /// that must still deliver every frame to a caller that keeps asking (a timed-out wait once
    /// left the stream needing two frames within one wait, and none ever came).
    #[test]
    #[ignore = "skipped: needs a V4L2 capture device (none here; vivid is not loaded)"]
    fn waits_shorter_than_the_frame_interval_still_get_frames() {
        let mut r = rig();
        let mut f = GrayFrame::default();
        let start = std::time::Instant::now();
        let (mut got, mut timeouts) = (0, 0);
        while start.elapsed() < Duration::from_secs(3) {
            let now = MonotonicClock.now_ns();
            match r.0.capture_after(now, Duration::from_millis(5), &mut f) {
                Ok(()) => {
                    assert!(f.stamp_ns >= now);
                    got += 1;
                }
                Err(e) => {
                    assert_eq!(e.kind(), ErrorKind::Timeout, "{e}");
                    timeouts += 1;
                }
            }
        }
        println!("5 ms waits for 3 s: {got} frames, {timeouts} timeouts");
        assert!(got >= 3, "{got} frames, {timeouts} timeouts");
    }
}

/// Without the `v4l2` feature the V4L2 camera is not built: reported as skipped, not passed.
#[cfg(not(feature = "v4l2"))]
#[test]
#[ignore = "skipped: the V4L2 camera is built with --features v4l2 only"]
fn v4l2_camera_conformance() {}
