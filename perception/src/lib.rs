//! Perception for slp: calibration of the overhead camera against the arm (paper eq. 1, and a
//! homography), identification of boxes in a grey image (threshold, Canny, contours, rotated
//! rectangles) and tracking them between frames (optimal assignment).
//!
//! Nothing is implemented yet: this crate is reserved by the architecture and is filled in by the
//! perception issue. It depends only on `slp-hal` (the `Camera` trait and the image types).
