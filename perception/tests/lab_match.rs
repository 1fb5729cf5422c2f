//! The lab file's boxes matched to a frame's detections ([`slp_perception::lab_match`]): the
//! assignments it finds, the errors it gives and their text, and, on random tables, that it
//! agrees with an enumeration of every assignment.

use proptest::prelude::*;
use slp_hal::{BoxFootprint, PlanarPose};
use slp_perception::identify::ImageRect;
use slp_perception::lab_match::{
    FileBox, MatchConfig, MatchError, Refusal, SeenBox, match_boxes, refusals,
};
use slp_perception::{PerceivedBox, Placement};

fn seen(x: f64, y: f64, l: f64, w: f64) -> SeenBox {
    SeenBox::footprint([x, y], l, w)
}

fn file(size_m: [f64; 3]) -> FileBox {
    FileBox {
        size_m,
        start_m: None,
    }
}

fn at(size_m: [f64; 3], start: [f64; 2]) -> FileBox {
    FileBox {
        size_m,
        start_m: Some(start),
    }
}

fn message(r: Result<Vec<usize>, MatchError>) -> String {
    match r {
        Ok(a) => panic!("expected an error, got the assignment {a:?}"),
        Err(e) => e.to_string(),
    }
}

const CFG: MatchConfig = MatchConfig {
    size_tolerance_m: 0.004,
    size_tolerance_rel: 0.03,
    split_size_tolerance_m: 0.008,
    compare_heights: false,
    height_tolerance_m: 0.015,
    start_tolerance_m: 0.10,
};

#[test]
fn the_constant_config_of_these_tests_is_the_default() {
    assert_eq!(CFG, MatchConfig::default());
}

/// A box takes a label by its rough position within the labeller's first gate; the match
/// takes a file's start as rough within the same distance.
#[test]
fn the_matchs_start_tolerance_is_the_labellers_first_gate() {
    assert_eq!(
        MatchConfig::default().start_tolerance_m,
        slp_perception::pipeline::LabelConfig::default().first_gate_m
    );
}

#[test]
fn unique_sizes_in_shuffled_order_are_matched() {
    let boxes = [
        file([0.10, 0.06, 0.05]),
        file([0.08, 0.08, 0.05]),
        file([0.12, 0.05, 0.05]),
        file([0.06, 0.04, 0.04]),
    ];
    // Measured a millimetre or two off, in another order.
    let dets = [
        seen(0.50, 0.20, 0.1215, 0.0490),
        seen(0.40, -0.10, 0.0595, 0.0410),
        seen(0.38, -0.15, 0.1012, 0.0608),
        seen(0.55, -0.02, 0.0810, 0.0795),
    ];
    assert_eq!(match_boxes(&dets, &boxes, &CFG), Ok(vec![2, 3, 0, 1]));
}

#[test]
fn a_footprint_seen_turned_by_90_degrees_still_matches() {
    // The file gives the sides width first; the detection is long side first.
    let boxes = [file([0.06, 0.10, 0.05]), file([0.05, 0.12, 0.05])];
    let dets = [seen(0.5, 0.1, 0.121, 0.051), seen(0.4, -0.1, 0.099, 0.061)];
    assert_eq!(match_boxes(&dets, &boxes, &CFG), Ok(vec![1, 0]));
}

#[test]
fn two_boxes_of_one_size_are_told_apart_by_one_start() {
    let size = [0.08, 0.06, 0.05];
    let boxes = [file([0.12, 0.05, 0.05]), file(size), at(size, [0.40, 0.10])];
    let dets = [
        seen(0.42, 0.13, 0.081, 0.060),
        seen(0.55, -0.20, 0.12, 0.05),
        seen(0.60, 0.15, 0.079, 0.061),
    ];
    // Detection 0 is 36 mm from box 2's start, detection 2 is 206 mm from it.
    assert_eq!(match_boxes(&dets, &boxes, &CFG), Ok(vec![1, 2, 0]));
}

#[test]
fn two_boxes_of_one_size_without_starts_are_ambiguous_naming_both() {
    let size = [0.08, 0.06, 0.05];
    let boxes = [file([0.12, 0.05, 0.05]), file(size), file(size)];
    let dets = [
        seen(0.42, 0.13, 0.081, 0.060),
        seen(0.55, -0.20, 0.12, 0.05),
        seen(0.60, 0.15, 0.079, 0.061),
    ];
    let e = match_boxes(&dets, &boxes, &CFG);
    assert!(
        matches!(&e, Err(MatchError::Ambiguous { boxes, detections, .. })
            if boxes == &[1, 2] && detections == &[0, 2]),
        "{e:?}"
    );
    assert_eq!(
        message(e),
        "boxes 1 and 2 could trade detections 0 and 2: they are both 80 x 60 x 50 mm, within \
         the size tolerance (6.4 mm) of either detection, and the file gives neither a start; \
         give a start for one of them"
    );
}

#[test]
fn a_start_near_both_detections_does_not_tell_them_apart_and_the_error_says_whose() {
    let size = [0.08, 0.06, 0.05];
    let boxes = [at(size, [0.50, 0.0]), file(size)];
    let dets = [seen(0.46, 0.0, 0.08, 0.06), seen(0.55, 0.0, 0.08, 0.06)];
    assert_eq!(
        message(match_boxes(&dets, &boxes, &CFG)),
        "boxes 0 and 1 could trade detections 0 and 1: they are both 80 x 60 x 50 mm, within \
         the size tolerance (6.4 mm) of either detection, and box 0's start is within the start \
         tolerance (100 mm) of the detections they trade; give a start for box 1"
    );
    // With both starts given, the boxes are too close for them.
    let boxes = [at(size, [0.50, 0.0]), at(size, [0.51, 0.0])];
    assert_eq!(
        message(match_boxes(&dets, &boxes, &CFG)),
        "boxes 0 and 1 could trade detections 0 and 1: they are both 80 x 60 x 50 mm, within \
         the size tolerance (6.4 mm) of either detection, and the starts of boxes 0 and 1 are \
         within the start tolerance (100 mm) of the detections they trade; give starts nearer \
         the boxes, or place the boxes farther apart"
    );
}

#[test]
fn boxes_of_close_sizes_and_heights_not_compared_are_ambiguous_and_say_so() {
    // 80 x 60 x 50 and 84 x 60 x 75 mm: a detection of 82 x 60 fits both footprints.
    let boxes = [file([0.08, 0.06, 0.05]), file([0.084, 0.06, 0.075])];
    let dets = [seen(0.4, 0.0, 0.082, 0.06), seen(0.6, 0.0, 0.082, 0.06)];
    assert_eq!(
        message(match_boxes(&dets, &boxes, &CFG)),
        "boxes 0 and 1 could trade detections 0 and 1: boxes 0 (80 x 60 x 50 mm) and 1 \
         (84 x 60 x 75 mm) fit each other's detections within the size tolerance (6.4 mm); \
         their heights differ, but heights are not compared (`compare_heights` is off), and the \
         file gives neither a start; give a start for one of them"
    );
    // Comparing measured heights tells them apart.
    let cfg = MatchConfig {
        compare_heights: true,
        ..CFG
    };
    let mut dets = dets;
    dets[0].height_m = Some(0.078);
    dets[1].height_m = Some(0.052);
    assert_eq!(match_boxes(&dets, &boxes, &cfg), Ok(vec![1, 0]));
    // Unless a height is not measured, or both are halfway between.
    let clause = |dets: &[SeenBox]| {
        let m = message(match_boxes(dets, &boxes, &cfg));
        m.split("; ").nth(1).unwrap_or_default().to_owned()
    };
    dets[0].height_m = None;
    dets[1].height_m = Some(0.0625);
    assert_eq!(
        clause(&dets),
        "their heights differ, but the camera did not measure them all, and the file gives \
         neither a start"
    );
    dets[0].height_m = Some(0.0625);
    dets[1].height_m = Some(0.0625);
    assert_eq!(
        clause(&dets),
        "their heights differ, but by less than the height tolerance (15 mm) from the heights \
         measured, and the file gives neither a start"
    );
}

#[test]
fn three_boxes_of_one_size_are_all_named() {
    let size = [0.07, 0.07, 0.05];
    let boxes = [file(size), file(size), file(size)];
    let dets = [
        seen(0.3, 0.0, 0.07, 0.07),
        seen(0.5, 0.0, 0.071, 0.069),
        seen(0.7, 0.0, 0.07, 0.07),
    ];
    let e = match_boxes(&dets, &boxes, &CFG);
    // Any two of them swap: the shortest cycle names two, the first two in file order.
    assert!(
        matches!(&e, Err(MatchError::Ambiguous { boxes, .. }) if boxes == &[0, 1]),
        "{e:?}"
    );
    assert!(message(e).contains("they are both 70 x 70 x 50 mm"));
}

#[test]
fn three_starts_each_between_two_detections_rotate_and_all_three_are_named() {
    // Detections at the corners of a triangle of 150 mm sides, each start at the middle of a
    // side: 75 mm from two detections and 130 mm from the third. Each box fits two detections,
    // and the only other assignment turns all three.
    let size = [0.08, 0.06, 0.05];
    let corner = |k: f64| {
        let a = k * std::f64::consts::TAU / 3.0;
        let r = 0.15 / 3f64.sqrt();
        [0.45 + r * a.cos(), r * a.sin()]
    };
    let mid = |a: [f64; 2], b: [f64; 2]| [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0];
    let c = [corner(0.0), corner(1.0), corner(2.0)];
    let boxes = [
        at(size, mid(c[0], c[1])),
        at(size, mid(c[1], c[2])),
        at(size, mid(c[2], c[0])),
    ];
    let dets = c.map(|p| seen(p[0], p[1], 0.08, 0.06));
    assert_eq!(
        message(match_boxes(&dets, &boxes, &CFG)),
        "boxes 0, 1 and 2 could trade detections 0, 1 and 2: they are all 80 x 60 x 50 mm, \
         within the size tolerance (6.4 mm) of any detection, and the starts of boxes 0, 1 and 2 \
         are within the start tolerance (100 mm) of the detections they trade; give starts \
         nearer the boxes, or place the boxes farther apart"
    );
    // A start at its first detection breaks the rotation.
    let mut exact = boxes;
    exact[0].start_m = Some(c[0]);
    assert_eq!(match_boxes(&dets, &exact, &CFG), Ok(vec![0, 1, 2]));
}

#[test]
fn a_detection_far_off_every_size_names_the_box_and_the_nearest_detection() {
    let boxes = [file([0.10, 0.06, 0.05]), file([0.08, 0.04, 0.05])];
    // Box 1 is seen 20 mm too long (say, a shadow); detection 0 is box 0.
    let dets = [seen(0.5, 0.1, 0.10, 0.06), seen(0.4, -0.2, 0.10, 0.041)];
    let e = match_boxes(&dets, &boxes, &CFG);
    assert!(
        matches!(
            &e,
            Err(MatchError::Unplaceable { index: 1, nearest: 1, refusals, .. })
                if matches!(refusals[..], [Refusal::Side { .. }])
        ),
        "{e:?}"
    );
    assert_eq!(
        message(e),
        "box 1 (80 x 40 x 50 mm) fits no detection: the nearest, detection 1 (100 x 41 mm at \
         (400, -200) mm), is refused: its length is 100 mm against the file's 80 mm (tolerance \
         6.4 mm)"
    );
}

#[test]
fn a_box_of_the_right_size_far_from_its_start_is_refused_for_its_start() {
    let boxes = [at([0.10, 0.06, 0.05], [0.30, 0.20])];
    let dets = [seen(0.45, 0.20, 0.10, 0.06)];
    assert_eq!(
        message(match_boxes(&dets, &boxes, &CFG)),
        "box 0 (100 x 60 x 50 mm) fits no detection: the nearest, detection 0 (100 x 60 mm at \
         (450, 200) mm), is refused: its centre is 150 mm from the file's start (tolerance \
         100 mm)"
    );
}

#[test]
fn boxes_that_fit_fewer_detections_than_they_are_are_named() {
    let size = [0.08, 0.06, 0.05];
    let boxes = [file(size), file(size), file([0.12, 0.05, 0.05])];
    // Both 80 x 60 boxes fit detection 2 only: detection 0 is measured 10 mm short.
    let dets = [
        seen(0.3, 0.1, 0.07, 0.06),
        seen(0.5, 0.0, 0.12, 0.05),
        seen(0.6, 0.2, 0.08, 0.06),
    ];
    let e = match_boxes(&dets, &boxes, &CFG);
    assert!(
        matches!(&e, Err(MatchError::Crowded { boxes, detections, left: 0, nearest: 0, .. })
            if boxes == &[0, 1] && detections == &[2]),
        "{e:?}"
    );
    assert_eq!(
        message(e),
        "boxes 0 and 1 fit only detection 2 between them; detection 0 (70 x 60 mm at (300, 100) \
         mm) is left over: the nearest of those boxes, box 0, refuses it: its length is 70 mm \
         against the file's 80 mm (tolerance 6.4 mm)"
    );
}

#[test]
fn fewer_detections_than_boxes_is_an_error_naming_the_unseen() {
    let boxes = [file([0.10, 0.06, 0.05]), file([0.08, 0.04, 0.05])];
    let dets = [seen(0.5, 0.1, 0.10, 0.06)];
    assert_eq!(
        message(match_boxes(&dets, &boxes, &CFG)),
        "the camera sees 1 box but the file has 2 boxes; no detection fits box 1 (80 x 40 x 50 mm)"
    );
    let dets = [seen(0.5, 0.1, 0.10, 0.06), seen(0.3, 0.1, 0.0805, 0.04)];
    let three = [boxes[0], boxes[1], file([0.10, 0.06, 0.05])];
    let e = match_boxes(&dets, &three, &CFG);
    assert!(
        matches!(&e, Err(MatchError::TooFewDetections { seen: 2, expected: 3, unseen })
            if unseen.is_empty()),
        "{e:?}"
    );
    assert!(message(e).contains("which is missing cannot be told"));
    assert!(matches!(
        match_boxes(&[], &boxes, &CFG),
        Err(MatchError::TooFewDetections { seen: 0, expected: 2, unseen }) if unseen.len() == 2
    ));
}

#[test]
fn more_detections_than_boxes_is_an_error_naming_the_extra() {
    let boxes = [file([0.10, 0.06, 0.05])];
    let dets = [seen(0.5, 0.1, 0.10, 0.06), seen(0.25, -0.3, 0.03, 0.02)];
    assert_eq!(
        message(match_boxes(&dets, &boxes, &CFG)),
        "the camera sees 2 boxes but the file has 1 box; no file box fits detection 1 (30 x 20 mm \
         at (250, -300) mm)"
    );
    let dets = [seen(0.5, 0.1, 0.10, 0.06), seen(0.25, -0.3, 0.10, 0.06)];
    assert!(message(match_boxes(&dets, &boxes, &CFG)).contains("which is extra cannot be told"));
    assert!(matches!(
        match_boxes(&dets, &[], &CFG),
        Err(MatchError::TooManyDetections {
            seen: 2,
            expected: 0,
            ..
        })
    ));
}

#[test]
fn a_known_height_off_the_file_fails_and_an_unmeasured_one_passes() {
    let cfg = MatchConfig {
        compare_heights: true,
        ..CFG
    };
    let boxes = [file([0.10, 0.06, 0.05])];
    let mut det = seen(0.5, 0.1, 0.10, 0.06);
    det.height_m = Some(0.08);
    assert_eq!(
        message(match_boxes(&[det], &boxes, &cfg)),
        "box 0 (100 x 60 x 50 mm) fits no detection: the nearest, detection 0 (100 x 60 x 80 mm \
         at (500, 100) mm), is refused: its height is 80 mm against the file's 50 mm \
         (tolerance 15 mm)"
    );
    // Not compared by default; and compared, an unmeasured height is no refusal.
    assert_eq!(match_boxes(&[det], &boxes, &CFG), Ok(vec![0]));
    det.height_m = None;
    assert_eq!(match_boxes(&[det], &boxes, &cfg), Ok(vec![0]));
}

#[test]
fn a_split_detection_gets_the_looser_footprint_tolerance() {
    let boxes = [file([0.08, 0.05, 0.04])];
    // 9 mm short along the side against its neighbour.
    let mut det = seen(0.45, 0.0, 0.071, 0.05);
    assert!(matches!(
        match_boxes(&[det], &boxes, &CFG),
        Err(MatchError::Unplaceable { .. })
    ));
    det.split = true;
    assert_eq!(match_boxes(&[det], &boxes, &CFG), Ok(vec![0]));
}

#[test]
fn non_finite_and_non_positive_inputs_are_errors() {
    let boxes = [file([0.10, 0.06, 0.05])];
    let ok = seen(0.5, 0.1, 0.10, 0.06);
    let mut nan_x = ok;
    nan_x.centre_m[0] = f64::NAN;
    assert_eq!(
        message(match_boxes(&[nan_x], &boxes, &CFG)),
        "detection 0: x_m is NaN, not a finite number"
    );
    let mut inf_h = ok;
    inf_h.height_m = Some(f64::INFINITY);
    assert!(matches!(
        match_boxes(&[ok, inf_h], &[boxes[0], boxes[0]], &CFG),
        Err(MatchError::BadValue {
            what: "detection",
            index: 1,
            field: "height_m",
            ..
        })
    ));
    let bad_start = at([0.10, 0.06, 0.05], [0.4, f64::NEG_INFINITY]);
    assert_eq!(
        message(match_boxes(&[ok], &[bad_start], &CFG)),
        "file box 0: start y is -inf, not a finite number"
    );
    let flat = file([0.10, 0.0, 0.05]);
    assert_eq!(
        message(match_boxes(&[ok], &[flat], &CFG)),
        "file box 0: size[1] is 0, not a positive size"
    );
    use slp_hal::Error as _;
    let e = match_boxes(&[nan_x], &boxes, &CFG).err();
    assert_eq!(e.map(|e| e.kind()), Some(slp_hal::ErrorKind::NotANumber));
}

#[test]
fn a_perceived_box_gives_its_height_only_from_a_3d_fit() {
    let b = PerceivedBox {
        id: usize::MAX,
        footprint: BoxFootprint::new(PlanarPose::new(0.4, -0.1, 0.3), 0.10, 0.06),
        height_m: Some(0.05),
        placement: Placement::Projective3d,
        split: false,
        image_rect: ImageRect {
            center_px: [320.0, 240.0],
            theta_rad: 0.3,
            length_px: 45.0,
            breadth_px: 27.0,
        },
    };
    let s = SeenBox::from(&b);
    assert_eq!(
        (s.centre_m, s.length_m, s.width_m, s.height_m, s.split),
        ([0.4, -0.1], 0.10, 0.06, Some(0.05), false)
    );
    let split = PerceivedBox {
        placement: Placement::SplitTop,
        split: true,
        ..b
    };
    let s = SeenBox::from(&split);
    assert_eq!((s.height_m, s.split), (None, true));
}

/// Every assignment of `n` boxes to `n` detections that `fits` allows, by enumeration.
fn feasible_assignments(fits: &[Vec<bool>]) -> Vec<Vec<usize>> {
    fn rec(
        i: usize,
        fits: &[Vec<bool>],
        used: &mut Vec<bool>,
        cur: &mut Vec<usize>,
        out: &mut Vec<Vec<usize>>,
    ) {
        if i == fits.len() {
            out.push(cur.clone());
            return;
        }
        for j in 0..used.len() {
            if fits[i][j] && !used[j] {
                used[j] = true;
                cur.push(j);
                rec(i + 1, fits, used, cur, out);
                cur.pop();
                used[j] = false;
            }
        }
    }
    let mut out = Vec::new();
    rec(
        0,
        fits,
        &mut vec![false; fits.len()],
        &mut Vec::new(),
        &mut out,
    );
    out
}

/// Sides on a grid 24 mm apart: two boxes on it that differ in a side differ by more than the
/// sum of their loosest (split) tolerances there, 22 mm at 112 and 88 mm.
const GRID_M: [f64; 4] = [0.040, 0.064, 0.088, 0.112];

fn distinct_table() -> impl Strategy<Value = Vec<(usize, usize)>> {
    let pairs: Vec<(usize, usize)> = (0..GRID_M.len())
        .flat_map(|l| (0..=l).map(move |w| (l, w)))
        .collect();
    proptest::sample::subsequence(pairs, 1..=8).prop_shuffle()
}

proptest! {
    /// Distinct boxes, measured within 0.9 of their tolerances (split or not, turned or not,
    /// heights compared or not), seen in any order, with starts for some, are matched back.
    #[test]
    fn distinct_boxes_perturbed_and_shuffled_are_matched_back(
        table in distinct_table(),
        seed in proptest::collection::vec(
            (0.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0, any::<[bool; 4]>(),
             (0.2f64..0.7, -0.3f64..0.3, 0.0f64..std::f64::consts::TAU, 0.0f64..1.0)),
            8,
        ),
        order in Just((0..8).collect::<Vec<usize>>()).prop_shuffle(),
        compare_heights in any::<bool>(),
    ) {
        let cfg = MatchConfig { compare_heights, ..CFG };
        let n = table.len();
        let mut boxes = Vec::new();
        let mut truth = Vec::new();
        for (k, &(l, w)) in table.iter().enumerate() {
            let (h, dl, dw, dh, [turn, split, with_h, with_start], (x, y, dir, r)) = seed[k];
            let (lm, wm, hm) = (GRID_M[l], GRID_M[w], 0.03 + 0.05 * h);
            let size_m = if turn { [wm, lm, hm] } else { [lm, wm, hm] };
            let tl = 0.9 * cfg.side_tolerance_m(lm, split);
            let tw = 0.9 * cfg.side_tolerance_m(wm, split);
            let start = [x + 0.9 * r * cfg.start_tolerance_m * dir.cos(),
                         y + 0.9 * r * cfg.start_tolerance_m * dir.sin()];
            boxes.push(FileBox { size_m, start_m: with_start.then_some(start) });
            truth.push(SeenBox {
                centre_m: [x, y],
                length_m: lm + dl * tl,
                width_m: wm + dw * tw,
                height_m: with_h.then_some(hm + 0.9 * dh * cfg.height_tolerance_m),
                split,
            });
        }
        let order: Vec<usize> = order.into_iter().filter(|&k| k < n).collect();
        let dets: Vec<SeenBox> = order.iter().map(|&k| truth[k]).collect();
        let want: Vec<usize> = (0..n)
            .map(|i| order.iter().position(|&k| k == i).unwrap_or(usize::MAX))
            .collect();
        prop_assert_eq!(match_boxes(&dets, &boxes, &cfg), Ok(want));
    }

    /// On crowded tables of few sizes and starts the matcher agrees with an enumeration of
    /// every assignment: one feasible is the match, several ambiguous (the named boxes trade
    /// their detections in one of them), none a box without a detection or a crowd.
    #[test]
    fn the_match_agrees_with_every_assignment_enumerated(
        table in proptest::collection::vec(
            (0usize..3, 0usize..3, proptest::option::of((0usize..3, 0usize..2))),
            0..=6,
        ),
        dets in proptest::collection::vec(
            (0usize..3, 0usize..3, 0usize..3, 0usize..2, any::<bool>()),
            6,
        ),
    ) {
        // Lengths 5 mm apart (within tolerance of their neighbours), positions 8 cm apart.
        let len = |k: usize| 0.08 + 0.005 * k as f64;
        let pos = |a: usize, b: usize| [0.3 + 0.08 * a as f64, 0.08 * b as f64];
        let n = table.len();
        let boxes: Vec<FileBox> = table
            .iter()
            .map(|&(l, w, s)| FileBox {
                size_m: [len(l), 0.05 + 0.005 * w as f64, 0.05],
                start_m: s.map(|(a, b)| pos(a, b)),
            })
            .collect();
        let seen: Vec<SeenBox> = dets[..n]
            .iter()
            .map(|&(l, w, a, b, split)| SeenBox {
                centre_m: pos(a, b),
                length_m: len(l),
                width_m: 0.05 + 0.005 * w as f64,
                height_m: None,
                split,
            })
            .collect();
        let fits: Vec<Vec<bool>> = boxes
            .iter()
            .map(|f| seen.iter().map(|s| refusals(s, f, &CFG).is_empty()).collect())
            .collect();
        let all = feasible_assignments(&fits);
        let got = match_boxes(&seen, &boxes, &CFG);
        match (all.len(), &got) {
            (1, Ok(a)) => prop_assert_eq!(a, &all[0]),
            (0, Err(MatchError::Unplaceable { index, .. })) => {
                prop_assert!(!fits[*index].contains(&true));
                prop_assert!(fits[..*index].iter().all(|row| row.contains(&true)));
            }
            (0, Err(MatchError::Crowded { boxes: crowd, detections, .. })) => {
                prop_assert_eq!(detections.len() + 1, crowd.len());
                for &i in crowd {
                    for (j, &f) in fits[i].iter().enumerate() {
                        prop_assert!(!f || detections.contains(&j));
                    }
                }
            }
            (k, Err(MatchError::Ambiguous { boxes: named, detections, .. })) if k > 1 => {
                // Some two assignments differ exactly on the named boxes.
                let differ = |a: &Vec<usize>, b: &Vec<usize>| -> Vec<usize> {
                    (0..n).filter(|&i| a[i] != b[i]).collect()
                };
                let swapped = |a: &Vec<usize>| all.iter().any(|b| &differ(a, b) == named);
                prop_assert!(all.iter().any(swapped));
                prop_assert!(named.len() >= 2);
                let trades = |a: &Vec<usize>| {
                    let mut t: Vec<usize> = named.iter().map(|&i| a[i]).collect();
                    t.sort_unstable();
                    &t == detections
                };
                prop_assert!(all.iter().any(trades));
            }
            (k, other) => prop_assert!(false, "{k} feasible assignments, got {other:?}"),
        }
    }
}
