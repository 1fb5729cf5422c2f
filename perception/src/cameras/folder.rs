//! A camera that plays the image files of a folder in file-name order.
//!
//! # Clock
//! A folder has no clock of its own: a file is exposed when it is read. Its frames are stamped
//! on a virtual clock that starts at [`FolderConfig::start_ns`] and advances by
//! [`FolderConfig::period_ns`] per file. A request for a frame at or after a stamp later than the
//! next one ([`Camera::capture_after`]) moves that clock forward to the stamp asked: the next file
//! is stamped with it and later files follow from there. So each request plays exactly one file
//! (a folder saved one frame per request in the lab replays one frame per request), it never
//! waits and never times out, and stamps always increase.

use std::path::{Path, PathBuf};
use std::time::Duration;

use slp_hal::{Camera, CameraInfo, GrayFrame, TimestampNs};

use super::CameraError;

/// What [`FolderCamera::capture`] does after the last file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum AtEnd {
    /// Every later capture is [`CameraError::EndOfFolder`].
    #[default]
    Stop,
    /// Start again with the first file (stamps keep growing).
    Loop,
}

/// How a [`FolderCamera`] plays.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FolderConfig {
    /// Stamp of the first frame.
    pub start_ns: TimestampNs,
    /// Time between frames: frame `k` (counting every capture, also across loops) is stamped
    /// `start_ns + k * period_ns`, unless [`Camera::capture_after`] moved the clock forward
    /// (see the module's "Clock").
    pub period_ns: u64,
    /// After the last file.
    pub at_end: AtEnd,
}

impl Default for FolderConfig {
    /// 30 frames per second from 0, stopping at the end.
    fn default() -> Self {
        Self {
            start_ns: 0,
            period_ns: 1_000_000_000 / 30,
            at_end: AtEnd::Stop,
        }
    }
}

/// Plays the `.png`, `.jpg` and `.jpeg` files of a folder (not its subfolders) in file-name
/// order, one per capture, as grey frames: how frames saved one by one in the lab are
/// replayed at a desk. Files are decoded by their content (a JPEG named `.png` plays), colour
/// images turned to grey. The first file fixes the resolution; a later file of another size is an
/// error, as is a file that does not decode (the error names the file; the next capture goes on
/// with the next file).
#[derive(Debug, Clone)]
pub struct FolderCamera {
    dir: PathBuf,
    files: Vec<PathBuf>,
    next: usize,
    /// The stamp of the next file played, on the folder's virtual clock.
    next_stamp_ns: TimestampNs,
    info: CameraInfo,
    cfg: FolderConfig,
    last: Option<usize>,
}

impl FolderCamera {
    /// Lists `dir`'s image files and decodes the first to learn the resolution.
    ///
    /// # Errors
    /// [`CameraError::FolderUnreadable`] when `dir` cannot be listed; [`CameraError::EmptyFolder`]
    /// when it holds no image file; [`CameraError::File`] when the first file does not decode.
    pub fn open(dir: &Path, cfg: FolderConfig) -> Result<Self, CameraError> {
        let unreadable = |e: std::io::Error| CameraError::FolderUnreadable {
            dir: dir.to_owned(),
            message: e.to_string(),
        };
        let mut files = Vec::new();
        for entry in std::fs::read_dir(dir).map_err(unreadable)? {
            let path = entry.map_err(unreadable)?.path();
            let image_ext = path.extension().is_some_and(|x| {
                ["png", "jpg", "jpeg"]
                    .iter()
                    .any(|e| x.eq_ignore_ascii_case(e))
            });
            if image_ext && path.is_file() {
                files.push(path);
            }
        }
        files.sort_by(|a, b| a.file_name().cmp(&b.file_name()));
        let Some(first) = files.first() else {
            return Err(CameraError::EmptyFolder {
                dir: dir.to_owned(),
            });
        };
        let (width_px, height_px) = load(first)?.dimensions();
        Ok(Self {
            dir: dir.to_owned(),
            files,
            next: 0,
            next_stamp_ns: cfg.start_ns,
            info: CameraInfo {
                width_px,
                height_px,
            },
            cfg,
            last: None,
        })
    }

    /// The files played, in order.
    #[must_use]
    pub fn files(&self) -> &[PathBuf] {
        &self.files
    }

    /// The file the last capture read (also when it failed), if any.
    #[must_use]
    pub fn last_file(&self) -> Option<&Path> {
        self.last.map(|i| self.files[i].as_path())
    }

    /// Files still to play before the end of the folder (or of this loop).
    #[must_use]
    pub fn remaining(&self) -> usize {
        self.files.len() - self.next
    }
}

fn load(path: &Path) -> Result<image::GrayImage, CameraError> {
    let file_err = |message: String| CameraError::File {
        path: path.to_owned(),
        message,
    };
    let bytes = std::fs::read(path).map_err(|e| file_err(e.to_string()))?;
    crate::decode_image(&bytes, &path.display().to_string()).map_err(|e| match e {
        crate::PerceptionError::Decode { message, .. } => file_err(message),
        other => file_err(other.to_string()),
    })
}

impl FolderCamera {
    /// Plays the next file into `frame`, stamped at or after `not_before_ns` on the folder's
    /// clock (see the module's "Clock").
    fn play(
        &mut self,
        not_before_ns: TimestampNs,
        frame: &mut GrayFrame,
    ) -> Result<(), CameraError> {
        if self.next == self.files.len() {
            match self.cfg.at_end {
                AtEnd::Stop => {
                    return Err(CameraError::EndOfFolder {
                        dir: self.dir.clone(),
                        played: self.files.len(),
                    });
                }
                AtEnd::Loop => self.next = 0,
            }
        }
        let index = self.next;
        self.next += 1;
        self.last = Some(index);
        let stamp_ns = self.next_stamp_ns.max(not_before_ns);
        self.next_stamp_ns = stamp_ns.saturating_add(self.cfg.period_ns);
        let path = &self.files[index];
        let img = load(path)?;
        let (w, h) = img.dimensions();
        if (w, h) != (self.info.width_px, self.info.height_px) {
            return Err(CameraError::SizeChanged {
                path: path.clone(),
                width_px: w,
                height_px: h,
                expected_width_px: self.info.width_px,
                expected_height_px: self.info.height_px,
            });
        }
        frame.width_px = w;
        frame.height_px = h;
        frame.stamp_ns = stamp_ns;
        frame.pixels.clear();
        frame.pixels.extend_from_slice(img.as_raw());
        Ok(())
    }
}

impl Camera for FolderCamera {
    type Error = CameraError;

    fn info(&self) -> CameraInfo {
        self.info
    }

    /// Decodes the next file into `frame`.
    ///
    /// # Errors
    /// [`CameraError::File`] for a file that cannot be read or decoded,
    /// [`CameraError::SizeChanged`] for one of another size than the first, and
    /// [`CameraError::EndOfFolder`] after the last file unless the camera loops. A failed file
    /// still counts as played (and its stamp as used); `frame` is left as it was.
    fn capture(&mut self, frame: &mut GrayFrame) -> Result<(), Self::Error> {
        self.play(0, frame)
    }

    /// Decodes the next file into `frame`, stamped at `not_before_ns` if that is later than the
    /// folder's clock (which then continues from there). Never waits, so `timeout` is not used.
    ///
    /// # Errors
    /// As [`FolderCamera::capture`]; never a timeout.
    fn capture_after(
        &mut self,
        not_before_ns: TimestampNs,
        _timeout: Duration,
        frame: &mut GrayFrame,
    ) -> Result<(), Self::Error> {
        self.play(not_before_ns, frame)
    }
}
