//! The `hal::Camera` conformance suite, written once and generic over the trait. Each camera's
//! test file stamps it out with `camera_conformance!(module_name, expression_making_a_fresh_rig)`,
//! where the rig is a [`CameraRig`]: the camera and whatever exposes frames to it. A camera is
//! done when the whole suite passes for it.
#![allow(clippy::unwrap_used, dead_code)]

use std::sync::mpsc;
use std::time::{Duration, Instant};

use slp_hal::{Camera, Error, ErrorKind, GrayFrame};

/// How a camera's clock answers a request for a frame later than any exposed so far.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CameraClock {
    /// The clock is outside the camera (the simulator's, a device's): such a frame is not there,
    /// and the request ends in an error of kind `Timeout` within its timeout.
    External,
    /// The camera has no clock of its own (a folder of files): its clock moves to the stamp
    /// asked and the next frame comes at once, stamped with it.
    Virtual,
}

/// One camera under test and what exposes frames to it.
pub trait CameraRig: Send + 'static {
    /// The camera.
    type Camera: Camera;
    /// How its clock answers requests for the future.
    const CLOCK: CameraClock;
    /// The camera under test.
    fn camera(&mut self) -> &mut Self::Camera;
    /// Makes a frame exposed at `stamp_ns` available to the camera (a scene handed or
    /// published; for a device, waiting until its clock passes the stamp); nothing for a camera
    /// with a virtual clock. Stamps grow from call to call.
    fn expose(&mut self, stamp_ns: u64);
    /// The stamp the suite's stamps count from: 0, or a device clock's time when the rig was
    /// made.
    fn origin_ns(&self) -> u64 {
        0
    }
    /// Where the camera's clock is now, for a device whose clock runs on its own (the suite's
    /// "later than any exposed" must be later than this); `None` for a rig whose clock is the
    /// stamps it exposes.
    fn clock_now_ns(&self) -> Option<u64> {
        None
    }
}

/// The longest any single call may take before it counts as a hang.
const HANG: Duration = Duration::from_secs(20);
/// What the suite allows past a timeout (scheduling on a loaded 2-core machine).
const SLACK: Duration = Duration::from_secs(2);

/// Runs `f` on the rig in another thread and fails the test (rather than hang it) when it takes
/// longer than [`HANG`].
fn within<R: CameraRig, T: Send + 'static>(
    mut rig: R,
    what: &str,
    f: impl FnOnce(&mut R) -> T + Send + 'static,
) -> (R, T) {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let t = f(&mut rig);
        let _ = tx.send((rig, t));
    });
    rx.recv_timeout(HANG)
        .unwrap_or_else(|_| panic!("{what}: the camera did not answer within {HANG:?}"))
}

/// Asserts that `frame` is a whole frame of the camera's size.
fn assert_whole<C: Camera>(cam: &C, frame: &GrayFrame, what: &str) {
    let info = cam.info();
    assert!(
        info.width_px > 0 && info.height_px > 0,
        "{what}: info {info:?}"
    );
    assert_eq!(
        (frame.width_px, frame.height_px),
        (info.width_px, info.height_px),
        "{what}: frame size against info"
    );
    assert_eq!(
        frame.pixels.len(),
        info.width_px as usize * info.height_px as usize,
        "{what}: pixels"
    );
}

/// Every frame, by `capture` or `capture_after`, has the size `info` gives.
pub fn frames_match_info<R: CameraRig>(rig: R) {
    within(rig, "frames_match_info", |rig| {
        let o = rig.origin_ns();
        rig.expose(o + 1_000_000);
        let mut f = GrayFrame::default();
        for k in 0..3 {
            rig.camera().capture(&mut f).unwrap();
            assert_whole(rig.camera(), &f, &format!("capture {k}"));
            rig.camera()
                .capture_after(o, Duration::from_secs(1), &mut f)
                .unwrap();
            assert_whole(rig.camera(), &f, &format!("capture_after {k}"));
        }
    });
}

/// `capture_after(t)` gives a frame stamped at or after `t`, and stamps never go back, also
/// when an earlier stamp is asked for afterwards.
pub fn stamps_are_at_or_after_the_asked_and_never_go_back<R: CameraRig>(rig: R) {
    within(rig, "stamps", |rig| {
        let o = rig.origin_ns();
        let mut f = GrayFrame::default();
        let mut last = 0u64;
        for k in 1..=5u64 {
            let t = o + k * 40_000_000;
            rig.expose(t);
            rig.camera()
                .capture_after(t, Duration::from_secs(2), &mut f)
                .unwrap_or_else(|e| panic!("frame at or after {t} ns: {e}"));
            assert!(
                f.stamp_ns >= t,
                "asked at or after {t} ns, got {}",
                f.stamp_ns
            );
            assert!(f.stamp_ns >= last, "stamp {} after {last}", f.stamp_ns);
            last = f.stamp_ns;
            // An earlier stamp asked for: a frame, not from the past.
            let earlier = t - 20_000_000;
            rig.camera()
                .capture_after(earlier, Duration::from_secs(2), &mut f)
                .unwrap();
            assert!(
                f.stamp_ns >= last,
                "asked at or after {earlier} ns: got {} after {last}",
                f.stamp_ns
            );
            last = f.stamp_ns;
        }
    });
}

/// A frame later than any exposed is, for an external clock, an error of kind `Timeout` within
/// the timeout (with a zero timeout too), and the camera delivers again once the frame is
/// exposed; for a virtual clock, a frame at once stamped as asked.
pub fn the_future_is_a_timeout_not_a_hang<R: CameraRig>(rig: R) {
    within(rig, "timeout", |rig| {
        let t = rig.origin_ns() + 200_000_000;
        rig.expose(t);
        let mut f = GrayFrame::default();
        rig.camera()
            .capture_after(t, Duration::from_secs(2), &mut f)
            .unwrap();
        // A device may take long over its first frame (streaming starts, warm-up frames): the
        // future counts from its clock, not from the stamp asked.
        let mut later = rig.clock_now_ns().map_or(t, |now| now.max(t));
        for timeout in [Duration::from_millis(300), Duration::ZERO] {
            later += 1_000_000_000;
            let start = Instant::now();
            let got = rig.camera().capture_after(later, timeout, &mut f);
            let took = start.elapsed();
            assert!(
                took <= timeout + SLACK,
                "a {timeout:?} timeout took {took:?}"
            );
            match R::CLOCK {
                CameraClock::External => {
                    let e = got.err().unwrap_or_else(|| {
                        panic!(
                            "a frame stamped {} ns, asked for one at or after {later} ns, came within {took:?} of a {timeout:?} timeout: before it was exposed",
                            f.stamp_ns
                        )
                    });
                    assert_eq!(e.kind(), ErrorKind::Timeout, "{e}");
                }
                CameraClock::Virtual => {
                    got.unwrap();
                    assert_eq!(
                        f.stamp_ns, later,
                        "a virtual clock moves to the stamp asked"
                    );
                    assert_whole(rig.camera(), &f, "the frame asked for");
                }
            }
        }
        if R::CLOCK == CameraClock::Virtual {
            return;
        }
        rig.expose(later);
        rig.camera()
            .capture_after(later, Duration::from_secs(2), &mut f)
            .unwrap();
        assert!(f.stamp_ns >= later);
        assert_whole(rig.camera(), &f, "after the timeouts");
    });
}

/// A capture reuses the frame's buffer: no reallocation when it is large enough, and a frame
/// that held something else (another size, a stamp) is replaced whole.
pub fn the_buffer_is_reused<R: CameraRig>(rig: R) {
    within(rig, "buffer", |rig| {
        let t = rig.origin_ns() + 5_000_000;
        rig.expose(t);
        let info = rig.camera().info();
        let n = info.width_px as usize * info.height_px as usize;
        let mut f = GrayFrame {
            width_px: 1,
            height_px: u32::try_from(2 * n).unwrap(),
            stamp_ns: u64::MAX,
            pixels: vec![7; 2 * n],
        };
        let ptr = f.pixels.as_ptr();
        rig.camera()
            .capture_after(t, Duration::from_secs(2), &mut f)
            .unwrap();
        assert_whole(rig.camera(), &f, "into a larger buffer");
        assert_eq!(f.pixels.as_ptr(), ptr, "the buffer was reallocated");
        assert_ne!(f.stamp_ns, u64::MAX, "the stamp was not set");
        rig.camera().capture(&mut f).unwrap();
        assert_eq!(
            f.pixels.as_ptr(),
            ptr,
            "the buffer was reallocated by capture"
        );
        assert_whole(rig.camera(), &f, "capture into the same buffer");
    });
}

/// Stamps the suite out for one camera rig.
#[macro_export]
macro_rules! camera_conformance {
    ($module:ident, $make:expr) => {
        mod $module {
            use super::*;
            #[test]
            fn frames_match_info() {
                $crate::common::camera_conformance::frames_match_info($make);
            }
            #[test]
            fn stamps_are_at_or_after_the_asked_and_never_go_back() {
                $crate::common::camera_conformance::stamps_are_at_or_after_the_asked_and_never_go_back($make);
            }
            #[test]
            fn the_future_is_a_timeout_not_a_hang() {
                $crate::common::camera_conformance::the_future_is_a_timeout_not_a_hang($make);
            }
            #[test]
            fn the_buffer_is_reused() {
                $crate::common::camera_conformance::the_buffer_is_reused($make);
            }
        }
    };
}
