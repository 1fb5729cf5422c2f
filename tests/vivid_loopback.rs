//! A frame rendered by the simulator goes out through a V4L2 output device and comes back
//! through the V4L2 capture code a lab camera uses: the kernel's vivid test driver loops its
//! HDMI output to its HDMI input (`slp_perception::cameras::loop_output_to_capture`), the frame
//! is written with `V4l2Output` and captured with `V4l2Camera`, and the perception node's box
//! identification finds every rendered box in it within the renderer's truth. Run on vivid in
//! the VM of `.ci/vm-tests.sh`; elsewhere (no device, or no `v4l2` feature) reported as skipped.
#![allow(missing_docs, clippy::unwrap_used)]

#[cfg(feature = "v4l2")]
mod common;

/// The loop on vivid's capture node `SLP_V4L2_DEVICE` (default `/dev/video0`) and its output
/// node `SLP_V4L2_OUTPUT` (default `/dev/video1`, vivid's output when its capture is node 0).
#[cfg(feature = "v4l2")]
mod v4l2 {
    use std::path::PathBuf;
    use std::time::{Duration, Instant};

    use slp_hal::{Camera, GrayFrame};
    use slp_perception::cameras::{V4l2Camera, V4l2Config, V4l2Output, loop_output_to_capture};
    use slp_perception::{IdentifyConfig, identify};
    use slp_sim::camera::{CameraModel, Renderer, SceneBox};
    use slp_sim::scenario::Scenario;

    /// Centre, side and angle bounds: those of the sub-pixel sides on rendered frames
    /// (`perception/examples/identify_frames.rs`: centre within half a pixel, sides within
    /// 1.25 px) with room for another scene, and the project's 1 degree angle target
    /// (`perception/tests/sim_accuracy.rs`).
    const CENTRE_PX: f64 = 1.0;
    const SIDE_PX: f64 = 1.5;
    const ANGLE_DEG: f64 = 1.0;

    fn node(var: &str, default: &str) -> PathBuf {
        std::env::var_os(var).map_or_else(|| PathBuf::from(default), PathBuf::from)
    }

    /// A box's top face in the image, from the renderer's camera model (its projected
    /// corners): centre, length, breadth (px), the length axis' angle from +u towards +v, and
    /// whether the box is square (its angle then defined modulo pi/2).
    struct Truth {
        centre: [f64; 2],
        length: f64,
        breadth: f64,
        theta: f64,
        square: bool,
    }

    fn truth_of(b: &SceneBox, model: &CameraModel) -> Truth {
        let c = b.corners();
        let p: Vec<[f64; 2]> = (4..8).map(|k| model.project(&c[k]).unwrap()).collect();
        let d = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).hypot(a[1] - b[1]);
        let s01 = (d(p[0], p[1]) + d(p[2], p[3])) / 2.0;
        let s12 = (d(p[1], p[2]) + d(p[3], p[0])) / 2.0;
        let (length, breadth, a, e) = if s01 >= s12 {
            (s01, s12, p[0], p[1])
        } else {
            (s12, s01, p[1], p[2])
        };
        Truth {
            centre: [
                p.iter().map(|q| q[0]).sum::<f64>() / 4.0,
                p.iter().map(|q| q[1]).sum::<f64>() / 4.0,
            ],
            length,
            breadth,
            theta: slp_perception::identify::wrap_half_pi((e[1] - a[1]).atan2(e[0] - a[0])),
            square: (b.size_m[0] - b.size_m[1]).abs() < 1e-9,
        }
    }

    /// Where two frames differ: the count of differing pixels and their bounding box.
    fn difference(a: &GrayFrame, b: &GrayFrame) -> (usize, Option<[u32; 4]>) {
        if (a.width_px, a.height_px) != (b.width_px, b.height_px) {
            return (a.pixels.len().max(b.pixels.len()), None);
        }
        let w = a.width_px as usize;
        let mut n = 0;
        let mut bb: Option<[u32; 4]> = None;
        for (i, (x, y)) in a.pixels.iter().zip(&b.pixels).enumerate() {
            if x != y {
                n += 1;
                let (u, v) = ((i % w) as u32, (i / w) as u32);
                bb = Some(bb.map_or([u, v, u, v], |[u0, v0, u1, v1]| {
                    [u0.min(u), v0.min(v), u1.max(u), v1.max(v)]
                }));
            }
        }
        (n, bb)
    }

    #[test]
    #[ignore = "skipped: needs vivid's capture and output nodes (none here; vivid is not loaded)"]
    fn boxes_written_to_vivids_output_are_found_in_its_capture_within_a_pixel_of_the_truth() {
        let capture = node("SLP_V4L2_DEVICE", "/dev/video0");
        let output = node("SLP_V4L2_OUTPUT", "/dev/video1");
        for dev in [&capture, &output] {
            assert!(
                dev.exists(),
                "skipped: no V4L2 device at {} (load vivid, or set SLP_V4L2_DEVICE and SLP_V4L2_OUTPUT)",
                dev.display()
            );
        }

        // The three-boxes scenario's boxes at their starts, as its camera sees them.
        let s = Scenario::builtin("three-boxes").unwrap();
        let [w, h] = s.camera.resolution;
        let mut renderer = Renderer::new(&s.camera, &s.table, s.seed).unwrap();
        let scene = crate::common::camera::start_scene(&s, 0);
        let mut rendered = GrayFrame::default();
        renderer.render(&scene, &mut rendered);
        let truth: Vec<Truth> = scene
            .boxes
            .iter()
            .map(|b| truth_of(b, renderer.model()))
            .collect();

        let setup = loop_output_to_capture(&capture, &output, w, h).unwrap();
        println!("vivid loop: {setup:?}");
        let cfg = V4l2Config {
            width_px: w,
            height_px: h,
            warmup_frames: 0,
            ..V4l2Config::default()
        };
        let mut cam = V4l2Camera::open(&capture, &cfg).unwrap();
        println!("{}: {:?}", capture.display(), cam.layout());
        // Nothing written yet: vivid shows its own test pattern, not the rendered frame.
        let mut got = GrayFrame::default();
        cam.capture(&mut got).unwrap();
        let (before, _) = difference(&got, &rendered);
        println!("before the output streams the capture differs in {before} pixels");
        assert!(
            before > rendered.pixels.len() / 2,
            "the capture shows the rendered frame before it was written ({before} pixels differ)"
        );

        let mut out = V4l2Output::open(&output, w, h).unwrap();
        println!("{}: {:?}", output.display(), out.layout());
        // vivid starts its output once two buffers are queued, and keeps showing the last.
        out.write(&rendered).unwrap();
        out.write(&rendered).unwrap();

        // Until the loop is live vivid shows its test pattern: wait for the written frame.
        let start = Instant::now();
        let mut frames = 0;
        loop {
            cam.capture(&mut got).unwrap();
            frames += 1;
            let (n, bb) = difference(&got, &rendered);
            if n == 0 {
                break;
            }
            assert!(
                start.elapsed() < Duration::from_secs(20),
                "after {frames} frames in {:?} the capture still differs from the written frame \
                 in {n} pixels (within {bb:?}): vivid does not loop, or draws over the looped frame",
                start.elapsed()
            );
            out.write(&rendered).unwrap();
        }
        println!(
            "the written frame came back after {frames} captured frames, {:?}",
            start.elapsed()
        );

        let id = identify(&got, &IdentifyConfig::default()).unwrap();
        assert_eq!(
            id.detections.len(),
            truth.len(),
            "detections {:?}, rejections {:?}",
            id.detections,
            id.rejections
        );
        let (mut worst_c, mut worst_s, mut worst_a) = (0.0f64, 0.0f64, 0.0f64);
        for (k, t) in truth.iter().enumerate() {
            let d = id
                .detections
                .iter()
                .min_by(|a, b| {
                    let da = (a.rect.center_px[0] - t.centre[0])
                        .hypot(a.rect.center_px[1] - t.centre[1]);
                    let db = (b.rect.center_px[0] - t.centre[0])
                        .hypot(b.rect.center_px[1] - t.centre[1]);
                    da.total_cmp(&db)
                })
                .unwrap();
            let r = d.rect;
            let centre = (r.center_px[0] - t.centre[0]).hypot(r.center_px[1] - t.centre[1]);
            let side = (r.length_px - t.length)
                .abs()
                .max((r.breadth_px - t.breadth).abs());
            let period = if t.square {
                std::f64::consts::FRAC_PI_2
            } else {
                std::f64::consts::PI
            };
            let angle = slp_hal::math::angle_error(t.theta, r.theta_rad, period).to_degrees();
            println!(
                "box {k}: centre {centre:.3} px, sides {side:.3} px, angle {angle:.3} deg \
                 (truth {:.1} x {:.1} px at ({:.1}, {:.1}), {:.2} deg)",
                t.length,
                t.breadth,
                t.centre[0],
                t.centre[1],
                t.theta.to_degrees()
            );
            assert!(centre <= CENTRE_PX, "box {k}: centre off by {centre} px");
            assert!(side <= SIDE_PX, "box {k}: a side off by {side} px");
            assert!(angle <= ANGLE_DEG, "box {k}: angle off by {angle} deg");
            worst_c = worst_c.max(centre);
            worst_s = worst_s.max(side);
            worst_a = worst_a.max(angle);
        }
        println!(
            "worst over {} boxes: centre {worst_c:.3} px, sides {worst_s:.3} px, angle {worst_a:.3} deg",
            truth.len()
        );
    }
}

/// Without the `v4l2` feature neither V4L2 side is built: reported as skipped, not passed.
#[cfg(not(feature = "v4l2"))]
#[test]
#[ignore = "skipped: the V4L2 output and camera are built with --features v4l2 only"]
fn vivid_loopback() {}
