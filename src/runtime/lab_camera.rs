//! [`LabCamera`]: the simulated lab's overhead camera seen from another process, a
//! [`slp_hal::Camera`] over the `lab/camera` topic that `slp sim serve` publishes its rendered
//! frames on (`slp run --camera sim-lab`).
//!
//! It is a lab camera in every way the stack can tell: it delivers grey frames of the lab
//! file's resolution, stamped on `CLOCK_MONOTONIC` (the clock of the arm's control node, as a
//! V4L2 camera's buffers are), at the rate the server renders them, and knows nothing of the
//! world behind them.

use std::time::{Duration, Instant};

use iceoryx2::node::Node;
use slp_hal::{Camera, CameraInfo, ErrorKind, GrayFrame, TimestampNs};

use crate::runtime::ipc::frames::{FrameInlet, FrameInletError};
use crate::runtime::ipc::topics;
use crate::runtime::ipc::{IpcError, Names, Svc, create_node};

/// The longest single sleep on the listener (the server notifies after each frame).
const WAIT_SLICE: Duration = Duration::from_millis(20);

/// The iceoryx2 instance `slp sim serve` publishes on unless told otherwise.
pub const DEFAULT_LAB_INSTANCE: &str = "sim-lab";

/// Why a [`LabCamera`] gave no frame.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum LabCameraError {
    /// Nothing exposed at or after `not_before_ns` arrived in time.
    #[error(
        "no frame from {path} exposed at or after {not_before_ns} ns within {waited_ms} ms \
         (newest: {newest_ns:?} ns; is `slp sim serve` running?)"
    )]
    Timeout {
        /// The service.
        path: String,
        /// The earliest exposure asked for, ns.
        not_before_ns: u64,
        /// How long it waited, ms.
        waited_ms: u64,
        /// The newest exposure received, ns.
        newest_ns: Option<u64>,
    },
    /// The link failed, or a frame's pixels did not match its header.
    #[error(transparent)]
    Link(#[from] FrameInletError),
    /// The server renders another resolution than the lab file's camera has.
    #[error(
        "{path}: frames of {got_w} x {got_h} px, but the lab file's camera is {want_w} x {want_h} px"
    )]
    Resolution {
        /// The service.
        path: String,
        /// Width received, px.
        got_w: u32,
        /// Height received, px.
        got_h: u32,
        /// Width expected, px.
        want_w: u32,
        /// Height expected, px.
        want_h: u32,
    },
}

impl slp_hal::Error for LabCameraError {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::Timeout { .. } => ErrorKind::Timeout,
            Self::Link(_) => ErrorKind::Communication,
            Self::Resolution { .. } => ErrorKind::Configuration,
        }
    }
}

/// The simulated lab's camera over iceoryx2 (see the module docs).
pub struct LabCamera {
    // Keeps the subscriber's node alive.
    _node: Node<Svc>,
    inlet: FrameInlet,
    info: CameraInfo,
    newest: GrayFrame,
    have: bool,
    received: u64,
}

impl std::fmt::Debug for LabCamera {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LabCamera")
            .field("path", &self.inlet.path())
            .field("info", &self.info)
            .field("received", &self.received)
            .finish_non_exhaustive()
    }
}

impl LabCamera {
    /// Subscribes to the lab camera of iceoryx2 instance `lab` (its own node,
    /// `slp-lab-camera-...`), expecting frames of `info`'s resolution. The server need not be
    /// up yet: frames are waited for by each capture.
    ///
    /// # Errors
    /// [`IpcError`] when the service or a port cannot be had (e.g. a server of another slp
    /// version holds the service with another payload).
    pub fn connect(lab: &Names, info: CameraInfo) -> Result<Self, IpcError> {
        let node = create_node(lab, "lab-camera")?;
        let inlet = FrameInlet::create(&node, lab, topics::LAB_CAMERA)?;
        Ok(Self {
            _node: node,
            inlet,
            info,
            newest: GrayFrame::default(),
            have: false,
            received: 0,
        })
    }

    /// Frames received so far.
    #[must_use]
    pub fn frames_received(&self) -> u64 {
        self.received
    }

    /// Takes what arrived; the newest frame kept.
    fn drain(&mut self) -> Result<(), LabCameraError> {
        match self.inlet.receive_newest(&mut self.newest) {
            Ok(Some(_)) => {
                self.received += 1;
                if (self.newest.width_px, self.newest.height_px)
                    != (self.info.width_px, self.info.height_px)
                {
                    self.have = false;
                    return Err(LabCameraError::Resolution {
                        path: self.inlet.path().to_owned(),
                        got_w: self.newest.width_px,
                        got_h: self.newest.height_px,
                        want_w: self.info.width_px,
                        want_h: self.info.height_px,
                    });
                }
                self.have = true;
                Ok(())
            }
            Ok(None) => Ok(()),
            Err(e) => {
                self.have = false;
                Err(e.into())
            }
        }
    }
}

impl Camera for LabCamera {
    type Error = LabCameraError;

    fn info(&self) -> CameraInfo {
        self.info
    }

    /// The newest frame received, or the first to arrive within 0 ms.
    ///
    /// # Errors
    /// As [`Camera::capture_after`].
    fn capture(&mut self, frame: &mut GrayFrame) -> Result<(), Self::Error> {
        self.capture_after(0, Duration::ZERO, frame)
    }

    /// The newest frame once one exposed at or after `not_before_ns` has arrived, sleeping on
    /// the server's notifications, at most `timeout`.
    ///
    /// # Errors
    /// [`LabCameraError::Timeout`] when none arrives in time, [`LabCameraError::Link`] for a
    /// failed or malformed sample, [`LabCameraError::Resolution`] for frames of another size.
    fn capture_after(
        &mut self,
        not_before_ns: TimestampNs,
        timeout: Duration,
        frame: &mut GrayFrame,
    ) -> Result<(), Self::Error> {
        let start = Instant::now();
        loop {
            self.drain()?;
            if self.have && self.newest.stamp_ns >= not_before_ns {
                frame.copy_from(&self.newest);
                return Ok(());
            }
            let elapsed = start.elapsed();
            if elapsed >= timeout {
                return Err(LabCameraError::Timeout {
                    path: self.inlet.path().to_owned(),
                    not_before_ns,
                    waited_ms: u64::try_from(elapsed.as_millis()).unwrap_or(u64::MAX),
                    newest_ns: self.have.then_some(self.newest.stamp_ns),
                });
            }
            self.inlet.wait((timeout - elapsed).min(WAIT_SLICE));
        }
    }
}

/// The keyword of `--camera` that names the simulated lab's camera.
pub const SIM_LAB_CAMERA: &str = "sim-lab";

/// The overhead camera of a mission on an arm (`--camera`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CameraSpec {
    /// A V4L2 capture device, e.g. `/dev/video0`.
    Device(std::path::PathBuf),
    /// The frames of `slp sim serve` on iceoryx2 instance `instance` (`sim-lab` or
    /// `sim-lab:INSTANCE`).
    SimLab {
        /// The server's iceoryx2 instance.
        instance: String,
    },
}

impl CameraSpec {
    /// `sim-lab` (the default instance), `sim-lab:INSTANCE`, or a device path.
    ///
    /// # Errors
    /// An empty value, or `sim-lab:` without an instance.
    pub fn parse(s: &str) -> Result<Self, String> {
        if s.is_empty() {
            return Err("an empty camera: give a V4L2 device (/dev/videoN) or sim-lab".to_owned());
        }
        if s == SIM_LAB_CAMERA {
            return Ok(Self::SimLab {
                instance: DEFAULT_LAB_INSTANCE.to_owned(),
            });
        }
        match s.strip_prefix("sim-lab:") {
            Some("") => Err(format!(
                "`{s}`: name the instance of `slp sim serve --instance NAME` after the colon"
            )),
            Some(instance) => Ok(Self::SimLab {
                instance: instance.to_owned(),
            }),
            None => Ok(Self::Device(s.into())),
        }
    }
}

impl std::fmt::Display for CameraSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Device(p) => write!(f, "{}", p.display()),
            Self::SimLab { instance } if instance == DEFAULT_LAB_INSTANCE => {
                f.write_str(SIM_LAB_CAMERA)
            }
            Self::SimLab { instance } => write!(f, "{SIM_LAB_CAMERA}:{instance}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_camera_is_the_simulated_labs_by_its_keyword_else_a_device() {
        assert_eq!(
            CameraSpec::parse("sim-lab"),
            Ok(CameraSpec::SimLab {
                instance: DEFAULT_LAB_INSTANCE.to_owned()
            })
        );
        assert_eq!(
            CameraSpec::parse("sim-lab:bench2"),
            Ok(CameraSpec::SimLab {
                instance: "bench2".to_owned()
            })
        );
        assert_eq!(
            CameraSpec::parse("/dev/video2"),
            Ok(CameraSpec::Device("/dev/video2".into()))
        );
        for spec in ["sim-lab", "sim-lab:bench2", "/dev/video2"] {
            assert_eq!(
                CameraSpec::parse(spec).map(|c| c.to_string()),
                Ok(spec.to_owned())
            );
        }
        let e = CameraSpec::parse("sim-lab:").unwrap_err();
        assert!(e.contains("--instance"), "{e}");
        let e = CameraSpec::parse("").unwrap_err();
        assert!(e.contains("empty"), "{e}");
    }
}
