//! Any `hal::Camera` feeds the perception node (`run_perception_with`, over real iceoryx2): the
//! simulator's `SimCamera` handed a scene, and a `FolderCamera` playing the same rendered frame
//! from a PNG file, give the same boxes at the scenario's start poses; camera errors become the
//! acks the node documents (a timeout or no camera: `NO_FRAME`; a folder played out:
//! `BAD_FRAME`). The node over a V4L2 device, as `slp run --camera DEV` runs it, answers from
//! the device's frames (`v4l2::`, run on vivid in the VM of `.ci/vm-tests.sh`).
#![allow(missing_docs, clippy::unwrap_used)]

use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use slp::runtime::ipc::messages::{
    ObjectListMsg, PerceptionAckMsg, PerceptionRequestKind, PerceptionRequestMsg, TrackedBox,
    perception_code,
};
use slp::runtime::ipc::{Names, Shutdown, Svc, create_node};
use slp::runtime::nodes::NodeError;
use slp::runtime::nodes::perception::{PerceptionOutcome, PerceptionSetup, run_perception_with};
use slp_hal::{Camera, GrayFrame, NoCamera};
use slp_perception::cameras::{AtEnd, FolderCamera, FolderConfig};
use slp_sim::SimCamera;
use slp_sim::camera::Renderer;
use slp_sim::scenario::Scenario;

mod common;

const POSITION_M: f64 = 0.002;

/// The perception node on its own thread over `camera`, calibrated, and the requester's ports.
struct Node {
    _node: iceoryx2::node::Node<Svc>,
    requests: Publisher<Svc, PerceptionRequestMsg, ()>,
    acks: Subscriber<Svc, PerceptionAckMsg, ()>,
    objects: Subscriber<Svc, ObjectListMsg, ()>,
    seq: u64,
    shutdown: Shutdown,
    handle: Option<JoinHandle<Result<PerceptionOutcome, NodeError>>>,
}

impl Node {
    fn start<C: Camera + 'static>(
        test: &str,
        s: &Scenario,
        camera: C,
        frame_timeout: Duration,
    ) -> Self {
        let labels = s.boxes.iter().map(|b| [b.start.x_m, b.start.y_m]).collect();
        let mut setup = PerceptionSetup::new(camera, labels, frame_timeout);
        setup.calibration = Some(common::camera::calibrate(s));
        setup.publish_frames = false;
        Self::run(test, move |names, sd| {
            run_perception_with(&names, &sd, setup)
        })
    }

    /// `node` on its own thread under the test's own instance, once it answers.
    fn run(
        test: &str,
        node: impl FnOnce(Names, Shutdown) -> Result<PerceptionOutcome, NodeError> + Send + 'static,
    ) -> Self {
        let names = Names::new(&format!("t{}-camnode-{test}", std::process::id())).unwrap();
        let me = create_node(&names, "test").unwrap();
        let common::perception::Requester {
            requests,
            acks,
            objects,
        } = common::perception::Requester::open(&me, &names);
        let shutdown = Shutdown::new();
        let handle = {
            let (names, sd) = (names.clone(), shutdown.clone());
            std::thread::spawn(move || node(names, sd))
        };
        let mut n = Self {
            _node: me,
            requests,
            acks,
            objects,
            seq: 0,
            shutdown,
            handle: Some(handle),
        };
        n.wait_until_up();
        n
    }

    /// Requests sent before the node subscribes are lost: ping with an unknown kind until one
    /// is answered.
    fn wait_until_up(&mut self) {
        let start = Instant::now();
        loop {
            assert!(start.elapsed() < Duration::from_secs(30), "no node");
            self.seq += 1;
            self.send(PerceptionRequestMsg {
                kind: 77,
                ..PerceptionRequestMsg::default()
            });
            std::thread::sleep(Duration::from_millis(20));
            if let Some(a) = self.acks.receive().unwrap() {
                assert_eq!(a.payload().code, perception_code::UNKNOWN_REQUEST);
                break;
            }
        }
        std::thread::sleep(Duration::from_millis(100));
        while self.acks.receive().unwrap().is_some() {}
    }

    fn send(&self, mut r: PerceptionRequestMsg) {
        r.seq = self.seq;
        self.requests.send_copy(r).unwrap();
    }

    /// Sends `r` and waits for its ack.
    fn request(&mut self, r: PerceptionRequestMsg) -> PerceptionAckMsg {
        self.seq += 1;
        self.send(r);
        let start = Instant::now();
        loop {
            assert!(start.elapsed() < Duration::from_secs(30), "no ack");
            match self.acks.receive().unwrap() {
                Some(a) if a.payload().seq == self.seq => break *a.payload(),
                Some(_) => {}
                None => std::thread::sleep(Duration::from_millis(1)),
            }
        }
    }

    /// Observes with frames at or after `not_before_ns`: the ack and the object list.
    fn observe(&mut self, not_before_ns: u64) -> (PerceptionAckMsg, Vec<TrackedBox>) {
        let ack = self.request(PerceptionRequestMsg {
            kind: PerceptionRequestKind::Observe as u32,
            not_before_ns,
            expected: 3,
            ..PerceptionRequestMsg::default()
        });
        let mut list = Vec::new();
        while let Some(o) = self.objects.receive().unwrap() {
            if o.payload().request_seq == self.seq {
                list = o.payload().boxes().collect();
            }
        }
        (ack, list)
    }

    fn stop(mut self) -> PerceptionOutcome {
        self.shutdown.request();
        self.handle.take().unwrap().join().unwrap().unwrap()
    }
}

/// The boxes at the scenario's start poses, ids in its order, within [`POSITION_M`].
fn assert_start_poses(s: &Scenario, ack: &PerceptionAckMsg, list: &[TrackedBox], what: &str) {
    assert_eq!(
        (ack.ok, ack.code, ack.value),
        (1, 0, 3.0),
        "{what}: {ack:?}"
    );
    let ids: Vec<u32> = list.iter().map(|b| b.id).collect();
    assert_eq!(ids, vec![0, 1, 2], "{what}");
    for b in list {
        let t = s.boxes[b.id as usize].start;
        let d = (b.pose.x_m - t.x_m).hypot(b.pose.y_m - t.y_m);
        assert!(d < POSITION_M, "{what}: box {} {:.2} mm off", b.id, d * 1e3);
    }
}

#[test]
fn a_sim_camera_and_a_folder_of_its_frame_feed_the_node_alike() {
    let s = Scenario::builtin("three-boxes").unwrap();

    // The simulator's camera, handed the start scene at 7 s.
    let mut sim = SimCamera::for_scenario(&s).unwrap();
    sim.set_scene(common::camera::start_scene(&s, 7_000_000_000));
    let mut node = Node::start("sim", &s, sim, Duration::from_millis(300));
    let (ack, from_sim) = node.observe(7_000_000_000);
    assert_eq!(ack.frame_stamp_ns, 7_000_000_000);
    assert_start_poses(&s, &ack, &from_sim, "sim camera");
    // Nothing newer can come: NO_FRAME, after the frame timeout.
    let start = Instant::now();
    let (ack, list) = node.observe(8_000_000_000);
    assert_eq!(
        (ack.ok, ack.code),
        (0, perception_code::NO_FRAME),
        "{ack:?}"
    );
    assert!(list.is_empty());
    assert!(start.elapsed() >= Duration::from_millis(300));
    let out = node.stop();
    // The pings of `wait_until_up` are failures too (unknown kind).
    assert_eq!(
        (out.observe, out.failures - out.unknown, out.frames),
        (2, 1, 1)
    );

    // The same first frame of the same renderer, saved as a PNG and played by a folder camera
    // that stops after it.
    let dir = std::env::temp_dir().join(format!("slp-camnode-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let mut f = GrayFrame::default();
    Renderer::new(&s.camera, &s.table, s.seed)
        .unwrap()
        .render(&common::camera::start_scene(&s, 0), &mut f);
    image::GrayImage::from_raw(f.width_px, f.height_px, f.pixels)
        .unwrap()
        .save(dir.join("frame-000.png"))
        .unwrap();
    let cfg = FolderConfig {
        at_end: AtEnd::Stop,
        ..FolderConfig::default()
    };
    let folder = FolderCamera::open(&dir, cfg).unwrap();
    let mut node = Node::start("folder", &s, folder, Duration::from_millis(300));
    // The folder's clock moves to the stamp asked.
    let (ack, from_folder) = node.observe(7_000_000_000);
    assert_eq!(ack.frame_stamp_ns, 7_000_000_000);
    assert_start_poses(&s, &ack, &from_folder, "folder camera");
    assert_eq!(from_folder, from_sim, "the same pixels give the same boxes");
    // Played out: BAD_FRAME at once (not a timeout).
    let (ack, _) = node.observe(8_000_000_000);
    assert_eq!(
        (ack.ok, ack.code),
        (0, perception_code::BAD_FRAME),
        "{ack:?}"
    );
    let out = node.stop();
    // The pings of `wait_until_up` are failures too (unknown kind).
    assert_eq!(
        (out.observe, out.failures - out.unknown, out.frames),
        (2, 1, 1)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn without_a_camera_every_frame_request_is_no_frame() {
    let s = Scenario::builtin("three-boxes").unwrap();
    let mut node = Node::start("none", &s, NoCamera, Duration::from_secs(5));
    let start = Instant::now();
    let (ack, list) = node.observe(0);
    assert_eq!(
        (ack.ok, ack.code),
        (0, perception_code::NO_FRAME),
        "{ack:?}"
    );
    assert!(list.is_empty());
    // At once: no camera is not a camera that is late.
    assert!(start.elapsed() < Duration::from_secs(4));
    let out = node.stop();
    // The pings of `wait_until_up` are failures too (unknown kind).
    assert_eq!(
        (out.observe, out.failures - out.unknown, out.frames),
        (1, 1, 0)
    );
}

/// A camera that answers every request with a timeout at once, counting the requests.
struct Impatient {
    calls: std::sync::Arc<std::sync::atomic::AtomicU64>,
}

/// Its only answer.
#[derive(Debug)]
struct NotYet;

impl std::fmt::Display for NotYet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("no frame yet")
    }
}

impl slp_hal::Error for NotYet {
    fn kind(&self) -> slp_hal::ErrorKind {
        slp_hal::ErrorKind::Timeout
    }
}

impl Camera for Impatient {
    type Error = NotYet;

    fn info(&self) -> slp_hal::CameraInfo {
        slp_hal::CameraInfo {
            width_px: 640,
            height_px: 480,
        }
    }

    fn capture(&mut self, _frame: &mut GrayFrame) -> Result<(), NotYet> {
        Err(NotYet)
    }

    fn capture_after(
        &mut self,
        _not_before_ns: u64,
        _timeout: Duration,
        _frame: &mut GrayFrame,
    ) -> Result<(), NotYet> {
        self.calls
            .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        Err(NotYet)
    }
}

/// Regression: a camera that answered Timeout without waiting was asked again at once, in a
/// spin on the perception thread, until the frame timeout. It is asked again after a pause: at
/// most one request per pause of the frame timeout, however fast the camera answers.
#[test]
fn a_camera_that_times_out_at_once_is_not_asked_in_a_spin() {
    let s = Scenario::builtin("one-box").unwrap();
    let calls = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
    let camera = Impatient {
        calls: calls.clone(),
    };
    let timeout = Duration::from_millis(200);
    let mut node = Node::start("impatient", &s, camera, timeout);
    let (ack, list) = node.observe(1_000_000_000);
    assert_eq!(
        (ack.ok, ack.code),
        (0, perception_code::NO_FRAME),
        "{ack:?}"
    );
    assert!(list.is_empty());
    node.stop();
    // The pause is 2 ms: at most 100 requests in 200 ms, and a couple at the edges.
    let n = calls.load(std::sync::atomic::Ordering::Relaxed);
    assert!((1..=102).contains(&n), "{n} requests in {timeout:?}");
}

/// The perception node as `slp run --camera DEV` runs it (`run_device_perception`, the lab file
/// `docs/lab/three-boxes.toml`) on the V4L2 device `SLP_V4L2_DEVICE` (default `/dev/video0`;
/// in CI the kernel's vivid in the VM of `.ci/vm-tests.sh`). Ignored so that it is reported as
/// skipped where there is no device.
#[cfg(feature = "v4l2")]
mod v4l2 {
    use super::*;
    use slp::runtime::nodes::perception::run_device_perception;
    use slp_hal::{Clock, MonotonicClock};
    use slp_sim::scenario::LabScenario;

    /// Each marker request is answered from a frame the device exposed at or after the
    /// request's `not_before_ns` (`CLOCK_MONOTONIC`, the real arm's clock), a marker found in
    /// it or not (vivid shows a test pattern, no marker); observing before a calibration is
    /// `NOT_CALIBRATED`; the node counts the frames it captured.
    #[test]
    #[ignore = "skipped: needs a V4L2 capture device (none here; vivid is not loaded)"]
    fn the_perception_node_of_slp_run_camera_answers_from_the_device() {
        let dev = std::env::var_os("SLP_V4L2_DEVICE")
            .map_or_else(|| std::path::PathBuf::from("/dev/video0"), Into::into);
        assert!(
            dev.exists(),
            "skipped: no V4L2 capture device at {} (load vivid or set SLP_V4L2_DEVICE)",
            dev.display()
        );
        let lab = LabScenario::from_toml_str(
            include_str!("../docs/lab/three-boxes.toml"),
            "three-boxes-lab",
        )
        .unwrap();
        let mut n = Node::run("v4l2", move |names, sd| {
            let seeing = slp::runtime::nodes::perception::Seeing::of(
                &slp::runtime::config::StackConfig::default(),
                Duration::from_secs(5),
            );
            run_device_perception(&names, &sd, &dev, &lab, seeing)
        });
        let mut last_ns = 0;
        for k in 0..3 {
            let not_before_ns = MonotonicClock.now_ns();
            let ack = n.request(PerceptionRequestMsg {
                kind: PerceptionRequestKind::Marker as u32,
                not_before_ns,
                point_m: [0.40, 0.05 * f64::from(k), 0.08],
                ..PerceptionRequestMsg::default()
            });
            println!("marker request {k}: {ack:?}");
            assert!(
                ack.ok == 1 || ack.code == perception_code::NO_MARKER,
                "a frame must come: {ack:?} ({})",
                perception_code::describe(ack.code)
            );
            assert!(
                ack.frame_stamp_ns >= not_before_ns,
                "{ack:?} before {not_before_ns}"
            );
            assert!(ack.frame_stamp_ns > last_ns, "frames go forward: {ack:?}");
            last_ns = ack.frame_stamp_ns;
        }
        let (ack, list) = n.observe(MonotonicClock.now_ns());
        assert_eq!(ack.code, perception_code::NOT_CALIBRATED, "{ack:?}");
        assert!(list.is_empty());
        let out = n.stop();
        assert_eq!(out.marker, 3);
        assert!(out.frames >= 3, "{out:?}");
        assert!(out.frames_published >= 3, "{out:?}");
    }
}

/// Without the `v4l2` feature the node over a V4L2 device is not built: reported as skipped,
/// not passed.
#[cfg(not(feature = "v4l2"))]
#[test]
#[ignore = "skipped: the perception node over a V4L2 device is built with --features v4l2 only"]
fn v4l2_perception_node() {}
