//! Perception for slp (paper section II): calibration of the overhead camera against the arm
//! ([`calib`]: the paper's affine map, eq. 1, a homography, and a full projective camera),
//! identification of boxes in a grey image ([`identify()`]: threshold, Canny, contours, rotated
//! rectangles, the paper's filters), blobs of touching boxes split into the boxes of known sizes
//! ([`split`]), boxes fitted in 3D ([`model3d`]) and tracking them between
//! frames ([`track`]: optimal assignment); hinges between boxes from their relative motion
//! ([`hinge`]: paper section III-C, and a rigid/revolute/free model comparison); the robot's
//! perception state across frames ([`pipeline`]: calibration pairs, boxes with the user's stable
//! ids); a lab file's boxes matched to the boxes first seen, by size and rough start
//! ([`lab_match`]); and the lab's cameras ([`cameras`]: the pixel formats webcams deliver, a
//! folder of PNG or JPEG files replayed, and a V4L2 device behind the `v4l2` feature).
//!
//! Its inputs are images and calibration point pairs only. It never sees the simulator's truth
//! and depends on no simulator crate (only `slp-hal` for the frame and footprint types); tests
//! compare its output with the truth from the outside.

pub mod calib;
pub mod cameras;
mod canny;
mod error;
pub mod hinge;
pub mod identify;
pub mod lab_match;
pub mod model3d;
pub mod pipeline;
mod runs;
pub mod split;
pub mod track;

use std::path::Path;

use serde::ser::{SerializeStruct, Serializer};
use slp_hal::{BoxFootprint, PlanarPose};

pub use calib::{Calibration, Correspondence, MapKind};
pub use cameras::{CameraError, FolderCamera};
pub use error::PerceptionError;
pub use hinge::{
    DetectedHinge, HingeConfig, HingeDetector, HingeMatrix, JointModel, PairModel, PaperJoint,
};
pub use identify::{
    Detection, Identification, Identifier, IdentifyConfig, ImageRect, identify, identify_image,
};
pub use lab_match::{FileBox, MatchConfig, MatchError, SeenBox, match_boxes};
pub use model3d::{Box3, FitConfig, fit_box};
pub use pipeline::{
    LabelConfig, Labeller, Observed, PerceivedBox, Pipeline, PipelineConfig, Placement,
};
pub use split::{ExpectedBox, SplitBox, SplitConfig};
pub use track::{Tracker, TrackerConfig};

/// Maps an image rectangle through `map` (image -> world plane) corner by corner: the box's top
/// face on the calibration plane, `pose.theta_rad` (the length axis) in `(-pi/2, pi/2]` and
/// `length_m >= width_m`.
#[must_use]
pub fn rect_to_plane(rect: &ImageRect, map: impl Fn([f64; 2]) -> [f64; 2]) -> BoxFootprint {
    let w = rect.corners().map(map);
    let d = |p: [f64; 2], q: [f64; 2]| (p[0] - q[0]).hypot(p[1] - q[1]);
    let v = [
        w[0][0] - w[1][0] + w[3][0] - w[2][0],
        w[0][1] - w[1][1] + w[3][1] - w[2][1],
    ];
    let mut l = (d(w[0], w[1]) + d(w[3], w[2])) / 2.0;
    let mut b = (d(w[0], w[3]) + d(w[1], w[2])) / 2.0;
    let mut th = v[1].atan2(v[0]);
    if b > l {
        std::mem::swap(&mut l, &mut b);
        th += std::f64::consts::FRAC_PI_2;
    }
    BoxFootprint::new(
        PlanarPose::new(
            w.iter().map(|p| p[0]).sum::<f64>() / 4.0,
            w.iter().map(|p| p[1]).sum::<f64>() / 4.0,
            identify::wrap_half_pi(th),
        ),
        l,
        b,
    )
}

/// Serialises a footprint flat, in the layout of the reports that print one from
/// [`rect_to_plane`] (`slp perceive --json`'s `plane`): `x_m`, `y_m`, `theta_rad`, `length_m`,
/// `breadth_m` (the footprint's `width_m`). For `#[serde(serialize_with = "...")]`.
///
/// # Errors
/// The serializer's.
pub fn serialize_plane_box<S: Serializer>(
    footprint: &BoxFootprint,
    serializer: S,
) -> Result<S::Ok, S::Error> {
    let mut s = serializer.serialize_struct("PlaneBox", 5)?;
    serialize_footprint_fields(&mut s, footprint)?;
    s.end()
}

/// The five fields of a footprint in the reports' flat layout (see [`serialize_plane_box`]).
fn serialize_footprint_fields<S: SerializeStruct>(
    s: &mut S,
    f: &BoxFootprint,
) -> Result<(), S::Error> {
    s.serialize_field("x_m", &f.pose.x_m)?;
    s.serialize_field("y_m", &f.pose.y_m)?;
    s.serialize_field("theta_rad", &f.pose.theta_rad)?;
    s.serialize_field("length_m", &f.length_m)?;
    s.serialize_field("breadth_m", &f.width_m)
}

/// Decodes an image file's bytes (PNG or JPEG, told apart by their content, not by a file name)
/// to grey. Colour images become their luma (the `image` crate's conversion).
///
/// # Errors
/// [`PerceptionError::Decode`] for bytes that are not a complete image of a supported format
/// (a JPEG without its end-of-image marker is truncated, and refused).
pub fn decode_image(bytes: &[u8], source_name: &str) -> Result<image::GrayImage, PerceptionError> {
    if bytes.starts_with(&[0xFF, 0xD8]) {
        cameras::convert::check_jpeg(bytes).map_err(|why| PerceptionError::Decode {
            source_name: source_name.to_owned(),
            message: why.to_owned(),
        })?;
    }
    image::load_from_memory(bytes)
        .map(|i| i.to_luma8())
        .map_err(|e| PerceptionError::Decode {
            source_name: source_name.to_owned(),
            message: e.to_string(),
        })
}

/// Reads and decodes an image file to grey.
///
/// # Errors
/// [`PerceptionError::Decode`] when the file cannot be read or decoded.
pub fn load_image(path: &Path) -> Result<image::GrayImage, PerceptionError> {
    let name = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| PerceptionError::Decode {
        source_name: name.clone(),
        message: e.to_string(),
    })?;
    decode_image(&bytes, &name)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Serialize;

    #[test]
    fn a_plane_box_serialises_flat_with_the_report_keys() {
        #[derive(Serialize)]
        struct Report {
            #[serde(serialize_with = "serialize_plane_box")]
            plane: BoxFootprint,
        }
        let plane = BoxFootprint::new(PlanarPose::new(0.5, -0.25, 0.75), 0.125, 0.0625);
        let json = serde_json::to_string(&Report { plane }).unwrap_or_default();
        assert_eq!(
            json,
            r#"{"plane":{"x_m":0.5,"y_m":-0.25,"theta_rad":0.75,"length_m":0.125,"breadth_m":0.0625}}"#
        );
    }
}
