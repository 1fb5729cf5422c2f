//! The robot's perception state across frames: the calibration point pairs collected so far and
//! the calibration solved from them, and the boxes tracked with stable ids (paper section II as
//! a whole: eq. 1 calibration, identification, tracking).
//!
//! Ids are the user's: [`Pipeline::new`] takes `labels`, a rough world `(x, y)` of each box
//! (in the simulator, the scenario's start positions), and box `i` is reported with id `i`. The
//! first frame that shows boxes matches them to the labels by the optimal assignment on distance
//! ([`crate::track::hungarian`]); later frames follow the boxes with the [`Tracker`]. A box the
//! tracker loses and finds again as a new track gets its label back by distance from where the
//! label was last seen (and by size). A label not seen in a frame is absent from that frame's
//! list, never invented.
//!
//! Orientations are continuous: each label's angle is the representative of the measured one
//! nearest its previous angle, modulo the box's symmetry (pi, or pi/2 for a square), so a box
//! turned by 100 degrees over several frames reads 100 degrees, not -80.
//!
//! Boxes that touch make one blob of the threshold mask; with the boxes' sizes
//! ([`Pipeline::set_sizes`], else each label's last measured footprint) and the labels' last
//! sightings, [`crate::split`] refits such a blob as the boxes it must hold. Those boxes are
//! placed at their known height (the projective camera's back-projection of the top face,
//! [`Placement::SplitTop`]) and reported with [`PerceivedBox::split`].
//!
//! On a lab table the start positions are not known: [`Pipeline::match_at_first_look`] takes
//! the lab file's boxes instead, and the first frame that shows boxes labels them by
//! [`crate::lab_match::match_boxes`] (by size, and by start where the file gives one); the
//! labels' rough positions are then the matched boxes' centres. A frame that does not match is
//! an error ([`PerceptionError::NoMatch`]) and the match is tried again on the next one.
//!
//! The logic that needs no image is in [`Labeller`], testable on world observations alone.

use image::GrayImage;
use serde::Serialize;
use serde::ser::{SerializeStruct, Serializer};
use slp_hal::BoxFootprint;

use crate::calib::{Calibration, Correspondence, MarkerConfig, find_marker};
use crate::identify::{Detection, Identification, Identifier, IdentifyConfig, ImageRect};
use crate::lab_match::{FileBox, MatchConfig, SeenBox, match_boxes};
use crate::model3d::{FitConfig, fit_box};
use crate::split::{ExpectedBox, SplitConfig, separate};
use crate::track::{Tracker, TrackerConfig, continue_angle, hungarian};
use crate::{PerceptionError, rect_to_plane, serialize_footprint_fields};

/// How labels are given to tracks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LabelConfig {
    /// A box takes a label never seen before only within this distance of the label's rough
    /// position, metres. Default 0.10.
    pub first_gate_m: f64,
    /// A new track takes back a label seen before only within this distance of where the label
    /// was last seen, metres (a push can move a box farther than the tracker's gate). Default
    /// 0.30.
    pub reentry_gate_m: f64,
    /// ... and only when its length and width are each within this of the label's last ones,
    /// metres. Default 0.01.
    pub reentry_size_tolerance_m: f64,
    /// Length and width closer than this make a square (symmetry pi/2), metres. Default 0.006
    /// (the tracker's).
    pub square_tolerance_m: f64,
}

impl Default for LabelConfig {
    fn default() -> Self {
        Self {
            first_gate_m: 0.10,
            reentry_gate_m: 0.30,
            reentry_size_tolerance_m: 0.01,
            square_tolerance_m: TrackerConfig::default().square_tolerance_m,
        }
    }
}

/// A label's state: where and how its box was last seen.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LabelState {
    /// Last observation, `theta_rad` continuous.
    pub last: BoxFootprint,
    /// Frames in which it was seen.
    pub frames_seen: u64,
}

/// One observation's label after [`Labeller::update`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Labelled {
    /// The label (the box's id).
    pub label: usize,
    /// The observation's angle continued from the label's previous one, radians.
    pub theta_rad: f64,
}

/// Tracks world observations and keeps the user's labels on them (see the module docs).
#[derive(Debug, Clone)]
pub struct Labeller {
    cfg: LabelConfig,
    labels: Vec<[f64; 2]>,
    tracker_cfg: TrackerConfig,
    tracker: Tracker,
    /// `(track id, label)`.
    label_of_track: Vec<(usize, usize)>,
    state: Vec<Option<LabelState>>,
}

impl Labeller {
    /// A labeller for boxes roughly at `labels` (world `(x, y)`, metres; box `i` gets id `i`).
    #[must_use]
    pub fn new(labels: Vec<[f64; 2]>, cfg: LabelConfig, tracker: TrackerConfig) -> Self {
        let n = labels.len();
        Self {
            cfg,
            labels,
            tracker_cfg: tracker,
            tracker: Tracker::new(tracker),
            label_of_track: Vec::new(),
            state: vec![None; n],
        }
    }

    /// The labels' rough positions.
    #[must_use]
    pub fn labels(&self) -> &[[f64; 2]] {
        &self.labels
    }

    /// Label `i`'s state, `None` until it has been seen.
    #[must_use]
    pub fn state(&self, label: usize) -> Option<&LabelState> {
        self.state.get(label).and_then(Option::as_ref)
    }

    /// Forgets every track and label state (the labels themselves stay).
    pub fn reset(&mut self) {
        self.tracker = Tracker::new(self.tracker_cfg);
        self.label_of_track.clear();
        self.state.iter_mut().for_each(|s| *s = None);
    }

    fn label_of(&self, track: usize) -> Option<usize> {
        self.label_of_track
            .iter()
            .find(|(t, _)| *t == track)
            .map(|&(_, l)| l)
    }

    /// Tracks this frame's observations and labels them: `out[k]` is observation `k`'s label and
    /// continued angle, `None` for a box no label fits (more boxes than labels, or one too far
    /// from every free label).
    pub fn update(&mut self, obs: &[BoxFootprint]) -> Vec<Option<Labelled>> {
        let (track_ids, _events) = self.tracker.update(obs);
        let mut label: Vec<Option<usize>> = track_ids.iter().map(|&t| self.label_of(t)).collect();
        let free: Vec<usize> = (0..self.labels.len())
            .filter(|l| !label.contains(&Some(*l)))
            .collect();
        let spare: Vec<usize> = (0..obs.len()).filter(|&k| label[k].is_none()).collect();
        if !free.is_empty() && !spare.is_empty() {
            // Cost: distance from the label's last sighting, else from its rough position; a
            // pair that fails its gate costs more than any that passes.
            let fits = |k: usize, l: usize| -> Option<f64> {
                let o = &obs[k];
                match &self.state[l] {
                    Some(s) => {
                        let d = o.centre_distance_m(&s.last);
                        let size = o.size_difference_m(&s.last);
                        (d <= self.cfg.reentry_gate_m && size <= self.cfg.reentry_size_tolerance_m)
                            .then_some(d)
                    }
                    None => {
                        let [x, y] = self.labels[l];
                        let d = (o.pose.x_m - x).hypot(o.pose.y_m - y);
                        (d <= self.cfg.first_gate_m).then_some(d)
                    }
                }
            };
            let cost: Vec<f64> = spare
                .iter()
                .flat_map(|&k| free.iter().map(move |&l| (k, l)))
                .map(|(k, l)| fits(k, l).unwrap_or(f64::INFINITY))
                .collect();
            let asg = hungarian(&cost, spare.len(), free.len());
            for (i, &col) in asg.iter().enumerate() {
                let Some(&l) = free.get(col) else { continue };
                let k = spare[i];
                if fits(k, l).is_none() {
                    continue;
                }
                self.label_of_track.retain(|&(_, ll)| ll != l);
                self.label_of_track.push((track_ids[k], l));
                label[k] = Some(l);
            }
        }
        // Drop the entries of tracks the tracker has forgotten.
        let tracks = self.tracker.tracks();
        self.label_of_track
            .retain(|(t, _)| tracks.iter().any(|tr| tr.id == *t));
        let mut out = Vec::with_capacity(obs.len());
        for (k, o) in obs.iter().enumerate() {
            let Some(l) = label[k] else {
                out.push(None);
                continue;
            };
            let period = o.symmetry_rad(self.cfg.square_tolerance_m);
            let prev = self.state[l].map_or(0.0, |s| s.last.pose.theta_rad);
            let theta_rad = continue_angle(o.pose.theta_rad, prev, period);
            let frames_seen = self.state[l].map_or(0, |s| s.frames_seen) + 1;
            let mut last = *o;
            last.pose.theta_rad = theta_rad;
            self.state[l] = Some(LabelState { last, frames_seen });
            out.push(Some(Labelled {
                label: l,
                theta_rad,
            }));
        }
        out
    }
}

/// Settings of a [`Pipeline`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PipelineConfig {
    /// Box identification.
    pub identify: IdentifyConfig,
    /// The calibration marker search.
    pub marker: MarkerConfig,
    /// The 3D box fit (with a projective camera).
    pub fit: FitConfig,
    /// Frame-to-frame tracking.
    pub tracker: TrackerConfig,
    /// Labelling.
    pub labels: LabelConfig,
    /// Splitting blobs of boxes that touch ([`crate::split`]).
    pub split: SplitConfig,
}

/// How a box was placed in the world.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Placement {
    /// Fitted as a box standing on the table with the projective camera ([`fit_box`]).
    Projective3d,
    /// Its top face mapped to the calibration plane by the chosen plane map
    /// ([`rect_to_plane`]).
    Plane,
    /// A box a split placed ([`crate::split`]): its top face back-projected with the projective
    /// camera onto the plane of its height (the known one, else the fit's prior).
    SplitTop,
}

/// A box the pipeline saw, with its label.
///
/// Serialised flat, in the layout of the reports that print it (the perception node's
/// `last_boxes`): `id`, `x_m`, `y_m`, `theta_rad`, `length_m`, `breadth_m` (the footprint's
/// `width_m`), `height_m`, `placement`, `split`, `image_rect`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PerceivedBox {
    /// The label: index into the pipeline's labels.
    pub id: usize,
    /// The footprint in the world, `length_m >= width_m`; `pose.theta_rad` is the length axis,
    /// continuous across frames (not wrapped).
    pub footprint: BoxFootprint,
    /// Height, metres (from the 3D fit; `None` with a plane map).
    pub height_m: Option<f64>,
    /// How it was placed.
    pub placement: Placement,
    /// It came from a split (of a merged contour by identification, or of a blob of touching
    /// boxes by [`crate::split`]): a side or more of it was not seen, weigh it lower.
    pub split: bool,
    /// The rectangle identification found, image pixels.
    pub image_rect: ImageRect,
}

impl Serialize for PerceivedBox {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let mut s = serializer.serialize_struct("PerceivedBox", 10)?;
        s.serialize_field("id", &self.id)?;
        serialize_footprint_fields(&mut s, &self.footprint)?;
        s.serialize_field("height_m", &self.height_m)?;
        s.serialize_field("placement", &self.placement)?;
        s.serialize_field("split", &self.split)?;
        s.serialize_field("image_rect", &self.image_rect)?;
        s.end()
    }
}

impl From<&PerceivedBox> for SeenBox {
    /// The height only from a 3D fit ([`Placement::Projective3d`]): a split box is placed at the
    /// height it was assumed to have, which is no measurement. A 3D fit's height is the fit's
    /// prior where no side face showed, which [`PerceivedBox`] does not say; hence heights are
    /// not compared by default ([`MatchConfig::compare_heights`]).
    fn from(b: &PerceivedBox) -> Self {
        Self {
            centre_m: [b.footprint.pose.x_m, b.footprint.pose.y_m],
            length_m: b.footprint.length_m,
            width_m: b.footprint.width_m,
            height_m: b
                .height_m
                .filter(|_| b.placement == Placement::Projective3d),
            split: b.split,
        }
    }
}

/// What one [`Pipeline::observe`] saw.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Observed {
    /// The frame's stamp, ns.
    pub stamp_ns: u64,
    /// The labelled boxes, by id.
    pub boxes: Vec<PerceivedBox>,
    /// Boxes no label fits (more boxes than labels, or far from every free label); their ids
    /// are meaningless (`usize::MAX`).
    pub unlabelled: Vec<PerceivedBox>,
    /// The identification of the frame (detections, rejections, marker), for drawing.
    pub identification: Identification,
}

/// The robot's perception state across frames (see the module docs).
#[derive(Debug, Clone)]
pub struct Pipeline {
    cfg: PipelineConfig,
    markers: Vec<Correspondence>,
    marker_resolution: Option<[u32; 2]>,
    calibration: Option<Calibration>,
    labeller: Labeller,
    /// Known `[length, width, height]` per label, metres.
    sizes: Vec<Option<[f64; 3]>>,
    /// Identification's buffers, kept between frames.
    identifier: Identifier,
    /// The lab file's boxes, until the first look has matched them.
    to_match: Option<(Vec<FileBox>, MatchConfig)>,
}

impl Pipeline {
    /// A pipeline for boxes roughly at `labels` (world `(x, y)`, metres; box `i` is reported with
    /// id `i`), not calibrated yet.
    #[must_use]
    pub fn new(labels: Vec<[f64; 2]>, cfg: PipelineConfig) -> Self {
        Self {
            cfg,
            markers: Vec::new(),
            marker_resolution: None,
            calibration: None,
            labeller: Labeller::new(labels, cfg.labels, cfg.tracker),
            sizes: Vec::new(),
            identifier: Identifier::new(),
            to_match: None,
        }
    }

    /// A pipeline for the boxes of a lab file, not calibrated yet: the first [`Self::observe`]
    /// that sees boxes matches them to `file` ([`match_boxes`] with `matching`) and labels them
    /// in file order; the sizes are the file's ([`Self::set_sizes`]).
    #[must_use]
    pub fn match_at_first_look(
        file: Vec<FileBox>,
        matching: MatchConfig,
        cfg: PipelineConfig,
    ) -> Self {
        let mut p = Self::new(Vec::new(), cfg);
        p.set_sizes(file.iter().map(|b| Some(b.size_m)).collect());
        p.to_match = Some((file, matching));
        p
    }

    /// Whether the lab file's boxes still wait for their first look.
    #[must_use]
    pub fn awaits_match(&self) -> bool {
        self.to_match.is_some()
    }

    /// Gives the boxes' sizes, `[length, width, height]` in metres per label (`None` or a
    /// missing entry: not known; a size that is not finite and positive counts as not known).
    /// The split of touching boxes ([`crate::split`]) fits boxes of these sizes, and places
    /// them at these heights; a label without one is fitted with its last measured footprint.
    pub fn set_sizes(&mut self, sizes: Vec<Option<[f64; 3]>>) {
        self.sizes = sizes
            .into_iter()
            .map(|s| s.filter(|s| s.iter().all(|v| v.is_finite() && *v > 0.0)))
            .collect();
    }

    /// The sizes given, per label.
    #[must_use]
    pub fn sizes(&self) -> &[Option<[f64; 3]>] {
        &self.sizes
    }

    /// The settings.
    #[must_use]
    pub fn config(&self) -> &PipelineConfig {
        &self.cfg
    }

    /// The labels' rough positions.
    #[must_use]
    pub fn labels(&self) -> &[[f64; 2]] {
        self.labeller.labels()
    }

    /// The tracking and labelling state.
    #[must_use]
    pub fn labeller(&self) -> &Labeller {
        &self.labeller
    }

    /// Finds the pusher's marker in `image` and keeps the pair with `world_m`, the pusher centre
    /// from forward kinematics; the marker's image point.
    ///
    /// # Errors
    /// [`PerceptionError::NotFinite`] for a non-finite `world_m`, [`PerceptionError::WrongSize`]
    /// when `image` differs in size from the earlier marker images,
    /// [`PerceptionError::MarkerNotFound`]. Nothing is kept on an error.
    pub fn add_marker(
        &mut self,
        image: &GrayImage,
        world_m: [f64; 3],
    ) -> Result<[f64; 2], PerceptionError> {
        if !world_m.iter().all(|v| v.is_finite()) {
            return Err(PerceptionError::NotFinite {
                what: "world",
                index: self.markers.len(),
            });
        }
        let size = [image.width(), image.height()];
        if let Some(r) = self.marker_resolution
            && r != size
        {
            return Err(wrong_size(size, r));
        }
        let image_px = find_marker(image, &self.cfg.marker)?;
        self.marker_resolution = Some(size);
        self.markers.push(Correspondence { world_m, image_px });
        Ok(image_px)
    }

    /// The point pairs kept so far, in the order they were added.
    #[must_use]
    pub fn markers(&self) -> &[Correspondence] {
        &self.markers
    }

    /// The size of the marker images, `None` before the first.
    #[must_use]
    pub fn marker_resolution(&self) -> Option<[u32; 2]> {
        self.marker_resolution
    }

    /// Forgets the point pairs (the calibration stays).
    pub fn clear_markers(&mut self) {
        self.markers.clear();
        self.marker_resolution = None;
    }

    /// Solves the calibration from the pairs kept so far, the last `held_out` held out, for
    /// images of `resolution`; the held-out residual of the chosen plane map, metres. The pairs
    /// stay (a later call with more of them solves again). Tracking carries on: a new
    /// calibration moves the boxes by the change of the map only.
    ///
    /// # Errors
    /// As [`Calibration::solve`] (too few or degenerate points, nothing held out);
    /// [`PerceptionError::WrongSize`] when `resolution` is not the marker images'. The previous
    /// calibration stays on an error.
    pub fn calibrate(
        &mut self,
        held_out: usize,
        resolution: [u32; 2],
    ) -> Result<f64, PerceptionError> {
        if let Some(r) = self.marker_resolution
            && r != resolution
        {
            return Err(wrong_size(resolution, r));
        }
        let split = self.markers.len().saturating_sub(held_out);
        let (fit, held) = self.markers.split_at(split);
        let cal = Calibration::solve(fit, held, resolution)?;
        let residual = cal.residual_m();
        self.calibration = Some(cal);
        Ok(residual)
    }

    /// The calibration, `None` before one was solved or set.
    #[must_use]
    pub fn calibration(&self) -> Option<&Calibration> {
        self.calibration.as_ref()
    }

    /// Uses a saved calibration (e.g. [`Calibration::from_json`]).
    pub fn set_calibration(&mut self, calibration: Calibration) {
        self.calibration = Some(calibration);
    }

    /// Forgets the tracks and the labels' states: the next frame with boxes is labelled from the
    /// labels' rough positions again.
    pub fn reset_tracking(&mut self) {
        self.labeller.reset();
    }

    /// Identifies the boxes in `image` (exposed at `stamp_ns`), splits blobs of touching boxes
    /// ([`crate::split`]), places each box in the world (a split's at its known height; else
    /// the 3D box fit when the calibration has a projective camera and the fit succeeds, else
    /// the plane map), tracks and labels them.
    ///
    /// # Errors
    /// [`PerceptionError::BadCalibration`] before a calibration was solved or set (with
    /// `source_name` `"pipeline"`), [`PerceptionError::WrongSize`] when `image` is not of the
    /// calibration's size, [`PerceptionError::NoMatch`] at a first look of a lab file's boxes
    /// that does not match them ([`Self::match_at_first_look`]), and as
    /// [`crate::identify_image`].
    pub fn observe(
        &mut self,
        image: &GrayImage,
        stamp_ns: u64,
    ) -> Result<Observed, PerceptionError> {
        let Some(cal) = &self.calibration else {
            return Err(not_calibrated());
        };
        let size = [image.width(), image.height()];
        if size != cal.resolution {
            return Err(wrong_size(size, cal.resolution));
        }
        let mut identification = Identification::default();
        self.identifier
            .identify_image_into(image, &self.cfg.identify, &mut identification)?;
        let expected = self.expected_boxes(cal);
        let splits = separate(
            image,
            &mut identification,
            &expected,
            &self.cfg.identify,
            &self.cfg.split,
        );
        let mut placed = Vec::with_capacity(identification.detections.len());
        for (k, det) in identification.detections.iter().enumerate() {
            if let Some(s) = splits.iter().find(|s| s.detection == k)
                && let Some(b) = self.place_split(det, s.label, cal)
            {
                placed.push(b);
                continue;
            }
            let b3 = cal
                .projective
                .as_ref()
                .and_then(|cam| fit_box(det, cam, &self.cfg.fit));
            let b = match b3 {
                Some(b) => PerceivedBox {
                    id: usize::MAX,
                    footprint: b.footprint,
                    height_m: Some(b.height_m),
                    placement: Placement::Projective3d,
                    split: det.split,
                    image_rect: det.rect,
                },
                None => PerceivedBox {
                    id: usize::MAX,
                    footprint: rect_to_plane(&det.rect, |uv| cal.image_to_plane(uv)),
                    height_m: None,
                    placement: Placement::Plane,
                    split: det.split,
                    image_rect: det.rect,
                },
            };
            placed.push(b);
        }
        self.match_file_boxes(&placed)?;
        let obs: Vec<BoxFootprint> = placed.iter().map(|b| b.footprint).collect();
        let labels = self.labeller.update(&obs);
        let mut boxes = Vec::with_capacity(placed.len());
        let mut unlabelled = Vec::new();
        for (mut b, l) in placed.into_iter().zip(labels) {
            match l {
                Some(l) => {
                    b.id = l.label;
                    b.footprint.pose.theta_rad = l.theta_rad;
                    boxes.push(b);
                }
                None => unlabelled.push(b),
            }
        }
        boxes.sort_by_key(|b| b.id);
        Ok(Observed {
            stamp_ns,
            boxes,
            unlabelled,
            identification,
        })
    }
}

impl Pipeline {
    /// At the first look of a lab file's boxes: labels at the centres of the boxes `placed`
    /// matched to the file's. Nothing to do otherwise.
    fn match_file_boxes(&mut self, placed: &[PerceivedBox]) -> Result<(), PerceptionError> {
        let Some((file, matching)) = &self.to_match else {
            return Ok(());
        };
        let seen: Vec<SeenBox> = placed.iter().map(SeenBox::from).collect();
        let det_of = match_boxes(&seen, file, matching)?;
        let labels = det_of.iter().map(|&j| seen[j].centre_m).collect();
        self.labeller = Labeller::new(labels, self.cfg.labels, self.cfg.tracker);
        self.to_match = None;
        Ok(())
    }

    /// Label `l`'s `[length, width, height]`: the size given, else its last footprint's with
    /// the fit's prior height.
    fn size_of(&self, l: usize) -> Option<[f64; 3]> {
        self.known_size(l).or_else(|| {
            self.labeller
                .state(l)
                .map(|s| [s.last.length_m, s.last.width_m, self.cfg.fit.height_prior_m])
        })
    }

    /// Label `l`'s size as given, `[length, width, height]` with `length >= width`.
    fn known_size(&self, l: usize) -> Option<[f64; 3]> {
        self.sizes.get(l).copied().flatten().map(|[a, b, h]| {
            let (long, short) = if a >= b { (a, b) } else { (b, a) };
            [long, short, h]
        })
    }

    /// The labels as the split sees them: top faces in the image where each was last seen (or
    /// at its rough position, of unknown angle), of its size.
    fn expected_boxes(&self, cal: &Calibration) -> Vec<ExpectedBox> {
        let mut out = Vec::new();
        for (l, rough) in self.labeller.labels().iter().enumerate() {
            let Some([len, wid, h]) = self.size_of(l) else {
                continue;
            };
            let last = self.labeller.state(l).map(|s| s.last.pose);
            let (x, y, th) =
                last.map_or((rough[0], rough[1], 0.0), |p| (p.x_m, p.y_m, p.theta_rad));
            let (s, c) = th.sin_cos();
            let corner = |a: f64, b: f64| {
                let (u, v) = (a * len / 2.0, b * wid / 2.0);
                [x + u * c - v * s, y + u * s + v * c]
            };
            let world = [
                corner(1.0, 1.0),
                corner(-1.0, 1.0),
                corner(-1.0, -1.0),
                corner(1.0, -1.0),
            ];
            let mut px = [[0.0; 2]; 4];
            let mut ok = true;
            for (p, w) in px.iter_mut().zip(world) {
                match world_to_image(cal, w, h) {
                    Some(q) => *p = q,
                    None => ok = false,
                }
            }
            if !ok {
                continue;
            }
            let d = |p: [f64; 2], q: [f64; 2]| (p[0] - q[0]).hypot(p[1] - q[1]);
            let l_px = (d(px[0], px[1]) + d(px[3], px[2])) / 2.0;
            let w_px = (d(px[0], px[3]) + d(px[1], px[2])) / 2.0;
            let v = [
                px[0][0] - px[1][0] + px[3][0] - px[2][0],
                px[0][1] - px[1][1] + px[3][1] - px[2][1],
            ];
            let centre = [
                px.iter().map(|p| p[0]).sum::<f64>() / 4.0,
                px.iter().map(|p| p[1]).sum::<f64>() / 4.0,
            ];
            let (size_px, turn) = if l_px >= w_px {
                ([l_px, w_px], 0.0)
            } else {
                ([w_px, l_px], std::f64::consts::FRAC_PI_2)
            };
            out.push(ExpectedBox {
                label: l,
                center_px: centre,
                theta_rad: last.map(|_| v[1].atan2(v[0]) + turn),
                size_px,
                size_known: self.known_size(l).is_some(),
            });
        }
        out
    }

    /// A split's box in the world: its top face back-projected at its height.
    fn place_split(
        &self,
        det: &Detection,
        label: usize,
        cal: &Calibration,
    ) -> Option<PerceivedBox> {
        let cam = cal.projective.as_ref()?;
        let h = self
            .size_of(label)
            .map_or(self.cfg.fit.height_prior_m, |s| s[2]);
        let footprint = rect_to_plane(&det.rect, |uv| {
            cam.back_project(uv, h).unwrap_or([f64::NAN, f64::NAN])
        });
        let p = footprint.pose;
        if !(p.x_m.is_finite() && p.y_m.is_finite() && footprint.length_m.is_finite()) {
            return None;
        }
        Some(PerceivedBox {
            id: usize::MAX,
            footprint,
            height_m: Some(h),
            placement: Placement::SplitTop,
            split: true,
            image_rect: det.rect,
        })
    }
}

/// The image point of world `w` at height `h`: projected with the projective camera, else the
/// chosen plane map inverted (Newton's method on it; the height is then the plane's).
fn world_to_image(cal: &Calibration, w: [f64; 2], h: f64) -> Option<[f64; 2]> {
    if let Some(cam) = &cal.projective {
        return cam.project([w[0], w[1], h]);
    }
    let mut uv = [
        f64::from(cal.resolution[0]) / 2.0,
        f64::from(cal.resolution[1]) / 2.0,
    ];
    for _ in 0..20 {
        let f = cal.image_to_plane(uv);
        let r = [f[0] - w[0], f[1] - w[1]];
        if r[0].hypot(r[1]) < 1e-7 {
            return Some(uv);
        }
        let fu = cal.image_to_plane([uv[0] + 1.0, uv[1]]);
        let fv = cal.image_to_plane([uv[0], uv[1] + 1.0]);
        let (a, b, c, d) = (fu[0] - f[0], fv[0] - f[0], fu[1] - f[1], fv[1] - f[1]);
        let det = a * d - b * c;
        if !det.is_finite() || det.abs() < 1e-15 {
            return None;
        }
        uv = [
            uv[0] - (d * r[0] - b * r[1]) / det,
            uv[1] - (-c * r[0] + a * r[1]) / det,
        ];
    }
    let f = cal.image_to_plane(uv);
    ((f[0] - w[0]).hypot(f[1] - w[1]) < 1e-5).then_some(uv)
}

fn wrong_size(got: [u32; 2], want: [u32; 2]) -> PerceptionError {
    PerceptionError::WrongSize {
        width_px: got[0],
        height_px: got[1],
        cal_width_px: want[0],
        cal_height_px: want[1],
    }
}

/// Until the crate's error has a variant of its own for it.
fn not_calibrated() -> PerceptionError {
    PerceptionError::BadCalibration {
        source_name: "pipeline".to_owned(),
        message: "not calibrated yet: solve or set a calibration before observing".to_owned(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, PI};

    fn o(x: f64, y: f64, th: f64, l: f64, w: f64) -> BoxFootprint {
        BoxFootprint::new(slp_hal::PlanarPose::new(x, y, th), l, w)
    }

    fn labeller() -> Labeller {
        Labeller::new(
            vec![[0.38, -0.15], [0.55, -0.02], [0.48, 0.22]],
            LabelConfig::default(),
            TrackerConfig::default(),
        )
    }

    fn ids(out: &[Option<Labelled>]) -> Vec<Option<usize>> {
        out.iter().map(|l| l.map(|l| l.label)).collect()
    }

    #[test]
    fn first_frame_matches_labels_by_optimal_assignment() {
        let mut lab = labeller();
        // Shuffled, a few cm off the rough positions.
        let out = lab.update(&[
            o(0.48, 0.20, 0.6, 0.12, 0.05),
            o(0.52, -0.05, 0.0, 0.08, 0.08),
            o(0.40, -0.13, 0.3, 0.10, 0.06),
        ]);
        assert_eq!(ids(&out), vec![Some(2), Some(1), Some(0)]);
        // They keep their ids as they move, reported in another order.
        let out = lab.update(&[
            o(0.41, -0.12, 0.35, 0.10, 0.06),
            o(0.49, 0.21, 0.62, 0.12, 0.05),
            o(0.53, -0.04, 0.01, 0.08, 0.08),
        ]);
        assert_eq!(ids(&out), vec![Some(0), Some(2), Some(1)]);
    }

    #[test]
    fn optimal_not_greedy() {
        // Two labels 6 cm apart. Greedy nearest-first would give the first detection label 0
        // (2.5 cm) and leave the second 9 cm from label 1; the optimum sums to 6.5 cm.
        let mut lab = Labeller::new(
            vec![[0.40, 0.0], [0.46, 0.0]],
            LabelConfig::default(),
            TrackerConfig::default(),
        );
        let out = lab.update(&[o(0.425, 0.0, 0.0, 0.1, 0.05), o(0.37, 0.0, 0.0, 0.1, 0.05)]);
        // Sum: (0.425 -> 1: 0.035) + (0.37 -> 0: 0.03) = 0.065 < (0.025 + 0.09).
        assert_eq!(ids(&out), vec![Some(1), Some(0)]);
    }

    #[test]
    fn missing_labels_are_absent_and_extra_boxes_unlabelled() {
        let mut lab = labeller();
        // Only box 1 shows, and a stray box far from every label.
        let out = lab.update(&[
            o(0.55, -0.02, 0.0, 0.08, 0.08),
            o(0.30, 0.30, 0.0, 0.1, 0.1),
        ]);
        assert_eq!(ids(&out), vec![Some(1), None]);
        assert!(lab.state(0).is_none() && lab.state(2).is_none());
        // Box 2 appears later near its rough position and gets its label.
        let out = lab.update(&[
            o(0.55, -0.02, 0.0, 0.08, 0.08),
            o(0.30, 0.30, 0.0, 0.1, 0.1),
            o(0.47, 0.23, 0.6, 0.12, 0.05),
        ]);
        assert_eq!(ids(&out), vec![Some(1), None, Some(2)]);
    }

    #[test]
    fn a_box_that_jumps_past_the_tracker_gate_keeps_its_label() {
        let mut lab = labeller();
        lab.update(&[
            o(0.38, -0.15, 0.3, 0.10, 0.06),
            o(0.55, -0.02, 0.0, 0.08, 0.08),
        ]);
        // Box 0 pushed 15 cm in one go (the tracker's gate is 8 cm) and turned 1 rad.
        let out = lab.update(&[
            o(0.55, -0.02, 0.0, 0.08, 0.08),
            o(0.38, 0.0, 1.3, 0.10, 0.06),
        ]);
        assert_eq!(ids(&out), vec![Some(1), Some(0)]);
        let th = out[1].map(|l| l.theta_rad).unwrap_or(f64::NAN);
        assert!((th - 1.3).abs() < 1e-12, "{th}");
    }

    #[test]
    fn angles_are_continuous_through_the_wrap() {
        let mut lab = labeller();
        let mut square = 0.0f64;
        // Box 0 turns 200 degrees in 10-degree steps; the square box 1 turns -100 degrees. The
        // measurements come wrapped, as identification gives them.
        for k in 0..=20 {
            let th0 = 0.3 + f64::from(k) * 10f64.to_radians();
            square = -f64::from(k) * 5f64.to_radians();
            let wrap = |a: f64, p: f64| a - p * (a / p).round();
            let out = lab.update(&[
                o(0.38, -0.15, wrap(th0, PI), 0.10, 0.06),
                // The square's measured length axis swaps now and then.
                o(
                    0.55,
                    -0.02,
                    wrap(square + FRAC_PI_2 * f64::from(k % 3), PI),
                    0.081,
                    0.079,
                ),
            ]);
            let a = out[0].map(|l| l.theta_rad).unwrap_or(f64::NAN);
            let b = out[1].map(|l| l.theta_rad).unwrap_or(f64::NAN);
            assert!((a - th0).abs() < 1e-9, "step {k}: {a} vs {th0}");
            assert!((b - square).abs() < 1e-9, "step {k}: {b} vs {square}");
        }
        assert!((square + 100f64.to_radians()).abs() < 1e-9);
    }

    #[test]
    fn a_perceived_box_serialises_flat_with_the_report_keys() {
        let b = PerceivedBox {
            id: 2,
            footprint: o(0.5, -0.25, 0.75, 0.125, 0.0625),
            height_m: Some(0.05),
            placement: Placement::Plane,
            split: false,
            image_rect: ImageRect {
                center_px: [320.0, 240.0],
                theta_rad: 0.5,
                length_px: 40.0,
                breadth_px: 20.0,
            },
        };
        let json = serde_json::to_string(&b).unwrap_or_default();
        assert_eq!(
            json,
            r#"{"id":2,"x_m":0.5,"y_m":-0.25,"theta_rad":0.75,"length_m":0.125,"breadth_m":0.0625,"height_m":0.05,"placement":"plane","split":false,"image_rect":{"center_px":[320.0,240.0],"theta_rad":0.5,"length_px":40.0,"breadth_px":20.0}}"#
        );
    }

    #[test]
    fn observing_needs_a_calibration() {
        let mut p = Pipeline::new(vec![[0.4, 0.0]], PipelineConfig::default());
        let img = GrayImage::new(64, 48);
        assert!(matches!(
            p.observe(&img, 0),
            Err(PerceptionError::BadCalibration { .. })
        ));
        assert!(matches!(
            p.add_marker(&img, [0.4, 0.0, 0.08]),
            Err(PerceptionError::MarkerNotFound { .. })
        ));
        assert!(matches!(
            p.add_marker(&img, [f64::NAN, 0.0, 0.08]),
            Err(PerceptionError::NotFinite { .. })
        ));
        assert!(p.markers().is_empty());
        assert!(p.calibrate(2, [64, 48]).is_err());
        assert!(p.calibration().is_none());
    }
}
