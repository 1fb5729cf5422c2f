//! The pair's geometry: the anchor's images, the articulated configuration, footprints and
//! the bend range the footprints leave free.

use slp_hal::PlanarPose;

use super::pair::{ArticulatedPose, BendRange, HingedPair, wrap};
use crate::error::{PlannerError, finite};
use crate::geometry::{Footprint, overlap};
use crate::push::rotate;

impl HingedPair {
    /// The anchor in the world as box `i` at `pose` carries it.
    #[must_use]
    pub fn anchor_world(&self, i: usize, pose: &PlanarPose) -> [f64; 2] {
        pose.transform_point(self.anchor_in_boxes[i.min(1)])
    }

    /// Distance between the anchor's two images, metres (0 for poses that respect the hinge).
    #[must_use]
    pub fn anchor_gap_m(&self, poses: &[PlanarPose; 2]) -> f64 {
        let a = self.anchor_world(0, &poses[0]);
        let b = self.anchor_world(1, &poses[1]);
        (a[0] - b[0]).hypot(a[1] - b[1])
    }

    /// Box `1 - known`'s pose when box `known` is at `pose` and the bend `theta_1 - theta_0` is
    /// `bend_rad`.
    #[must_use]
    pub fn other_pose(&self, known: usize, pose: &PlanarPose, bend_rad: f64) -> PlanarPose {
        let k = known.min(1);
        let o = 1 - k;
        let theta = if k == 0 {
            pose.theta_rad + bend_rad
        } else {
            pose.theta_rad - bend_rad
        };
        let anchor = pose.transform_point(self.anchor_in_boxes[k]);
        let arm = rotate(theta, self.anchor_in_boxes[o]);
        PlanarPose::new(anchor[0] - arm[0], anchor[1] - arm[1], theta)
    }

    /// Both poses of an articulated configuration.
    #[must_use]
    pub fn poses(&self, cfg: &ArticulatedPose) -> [PlanarPose; 2] {
        [cfg.base, self.other_pose(0, &cfg.base, cfg.bend_rad)]
    }

    /// The articulated configuration of two observed poses (box 0's pose, the bend; box 1's
    /// position is not used: see [`HingedPair::anchor_gap_m`] for how far it is off).
    #[must_use]
    pub fn config(poses: &[PlanarPose; 2]) -> ArticulatedPose {
        ArticulatedPose {
            base: poses[0],
            bend_rad: wrap(poses[1].theta_rad - poses[0].theta_rad),
        }
    }

    /// Both footprints of a configuration (for collision checks against other objects).
    #[must_use]
    pub fn footprints(&self, cfg: &ArticulatedPose) -> [Footprint; 2] {
        let [a, b] = self.poses(cfg);
        [
            Footprint::new(a, self.sizes[0]),
            Footprint::new(b, self.sizes[1]),
        ]
    }

    /// Whether the two footprints come closer than `margin_m` at `bend_rad` (interiors overlap
    /// for `margin_m <= 0`).
    #[must_use]
    pub fn self_overlap(&self, bend_rad: f64, margin_m: f64) -> bool {
        let [a, b] = self.footprints(&ArticulatedPose {
            base: PlanarPose::default(),
            bend_rad,
        });
        overlap(&a, &b, margin_m)
    }

    /// The connected range of bends around `bend_rad` over which the footprints keep
    /// `margin_m` apart: scanned in 0.01 rad steps either way, each end refined by bisection to
    /// 1e-9 rad.
    ///
    /// # Errors
    /// [`PlannerError::NotFinite`]; [`PlannerError::BadParameter`] when the footprints already
    /// collide at `bend_rad`.
    pub fn bend_range(&self, bend_rad: f64, margin_m: f64) -> Result<BendRange, PlannerError> {
        finite(bend_rad, "bend")?;
        finite(margin_m, "margin")?;
        if self.self_overlap(bend_rad, margin_m) {
            return Err(PlannerError::BadParameter {
                name: "bend_rad",
                value: bend_rad,
                expected: "a bend at which the two boxes do not collide",
            });
        }
        let step = 0.01;
        let n = (std::f64::consts::TAU / step).ceil() as usize;
        let mut ends = [0.0; 2];
        for (e, dir) in ends.iter_mut().zip([-1.0, 1.0]) {
            let hit =
                (1..=n).find(|&k| self.self_overlap(bend_rad + dir * step * k as f64, margin_m));
            let Some(k) = hit else {
                return Ok(BendRange::Free);
            };
            let (mut free, mut hit) = (
                bend_rad + dir * step * (k - 1) as f64,
                bend_rad + dir * step * k as f64,
            );
            while (hit - free).abs() > 1e-9 {
                let mid = 0.5 * (free + hit);
                if self.self_overlap(mid, margin_m) {
                    hit = mid;
                } else {
                    free = mid;
                }
            }
            *e = free;
        }
        Ok(BendRange::Limited {
            lo_rad: ends[0],
            hi_rad: ends[1],
        })
    }
}
