//! A camera that plays a folder of image files in name order (PNG), for replaying a lab session
//! at a desk: each [`Camera::capture`] delivers the next file as a grey frame. Stamps are the
//! frame index times a fixed period.

use std::path::{Path, PathBuf};

use slp_hal::{Camera, CameraInfo, ErrorKind, GrayFrame};

use crate::{PerceptionError, load_image};

impl slp_hal::Error for PerceptionError {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::Decode { .. } | Self::BadFrame { .. } | Self::WrongSize { .. } => {
                ErrorKind::Communication
            }
            Self::BadConfig { .. } | Self::BadCalibration { .. } => ErrorKind::Configuration,
            Self::NotFinite { .. } => ErrorKind::NotANumber,
            _ => ErrorKind::Other,
        }
    }
}

/// Plays the `.png` files of a folder in name order.
#[derive(Debug, Clone)]
pub struct FolderCamera {
    files: Vec<PathBuf>,
    next: usize,
    info: CameraInfo,
    period_ns: u64,
}

impl FolderCamera {
    /// Lists `dir`'s PNG files; the first one fixes the resolution every later one must have.
    /// `period_ns` spaces the frames' stamps.
    ///
    /// # Errors
    /// [`PerceptionError::Decode`] when the folder cannot be read, holds no PNG file, or its first
    /// file does not decode.
    pub fn open(dir: &Path, period_ns: u64) -> Result<Self, PerceptionError> {
        let decode = |message: String| PerceptionError::Decode {
            source_name: dir.display().to_string(),
            message,
        };
        let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
            .map_err(|e| decode(e.to_string()))?
            .filter_map(Result::ok)
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|x| x.eq_ignore_ascii_case("png")))
            .collect();
        files.sort();
        let Some(first) = files.first() else {
            return Err(decode("no .png file in the folder".to_owned()));
        };
        let (w, h) = load_image(first)?.dimensions();
        Ok(Self {
            files,
            next: 0,
            info: CameraInfo {
                width_px: w,
                height_px: h,
            },
            period_ns,
        })
    }

    /// Files still to play.
    #[must_use]
    pub fn remaining(&self) -> usize {
        self.files.len() - self.next
    }
}

impl Camera for FolderCamera {
    type Error = PerceptionError;

    fn info(&self) -> CameraInfo {
        self.info
    }

    /// # Errors
    /// [`PerceptionError::Decode`] after the last file or for a file that does not decode;
    /// [`PerceptionError::WrongSize`] for a file of another size than the first.
    fn capture(&mut self, frame: &mut GrayFrame) -> Result<(), Self::Error> {
        let Some(path) = self.files.get(self.next) else {
            return Err(PerceptionError::Decode {
                source_name: "folder camera".to_owned(),
                message: format!("played all {} files", self.files.len()),
            });
        };
        let index = self.next as u64;
        self.next += 1;
        let img = load_image(path)?;
        let (w, h) = img.dimensions();
        if (w, h) != (self.info.width_px, self.info.height_px) {
            return Err(PerceptionError::WrongSize {
                width_px: w,
                height_px: h,
                cal_width_px: self.info.width_px,
                cal_height_px: self.info.height_px,
            });
        }
        frame.width_px = w;
        frame.height_px = h;
        frame.stamp_ns = index.saturating_mul(self.period_ns);
        frame.pixels.clear();
        frame.pixels.extend_from_slice(img.as_raw());
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plays_in_order_and_refuses_bad_files() {
        let dir = std::env::temp_dir().join(format!("slp-folder-cam-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for (i, name) in ["b.png", "a.png", "c.png"].iter().enumerate() {
            image::GrayImage::from_pixel(8, 6, image::Luma([i as u8 * 10]))
                .save(dir.join(name))
                .unwrap();
        }
        image::GrayImage::new(4, 4).save(dir.join("d.png")).unwrap();
        std::fs::write(dir.join("e.png"), b"\x89PNG truncated").unwrap();
        std::fs::write(dir.join("notes.txt"), b"ignored").unwrap();
        let mut cam = FolderCamera::open(&dir, 1_000).unwrap();
        assert_eq!(cam.info().width_px, 8);
        assert_eq!(cam.remaining(), 5);
        let mut f = GrayFrame::default();
        let mut greys = Vec::new();
        for _ in 0..3 {
            cam.capture(&mut f).unwrap();
            greys.push(f.pixels[0]);
        }
        // a, b, c: written with 10, 0, 20.
        assert_eq!(greys, vec![10, 0, 20]);
        assert_eq!(f.stamp_ns, 2_000);
        assert!(matches!(
            cam.capture(&mut f),
            Err(PerceptionError::WrongSize { .. })
        ));
        let e = cam.capture(&mut f).unwrap_err();
        assert_eq!(slp_hal::Error::kind(&e), ErrorKind::Communication);
        assert!(cam.capture(&mut f).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
        assert!(FolderCamera::open(&dir, 1).is_err());
    }
}
