//! [`SceneTap`]: the simulator's view for the simulated camera, handed from the control thread
//! (which owns the [`Sim`] through [`crate::SimArm`]) to any other thread without locks.
//!
//! The control thread writes a fixed-size snapshot after every physics step; readers take the
//! newest one. It is a sequence lock over atomic words: the writer never waits and never
//! allocates, a reader retries while a write is in progress (a few hundred nanoseconds at most).
//! Only the simulator needs it: a real camera sees the world by itself.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering, fence};

use slp_hal::{PlanarPose, TimestampNs};

use crate::Sim;

/// Most boxes a snapshot holds.
pub const TAP_MAX_BOXES: usize = 16;

/// Words: stamp, count, pusher flag, 4 per box, pusher centre (3) and radius.
const WORDS: usize = 3 + 4 * TAP_MAX_BOXES + 4;

/// One snapshot: what the simulated camera needs (box sizes come from the scenario).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TapScene {
    /// Simulated time, ns.
    pub stamp_ns: TimestampNs,
    /// Boxes used.
    pub count: usize,
    /// Box `i`: footprint pose.
    pub poses: [PlanarPose; TAP_MAX_BOXES],
    /// Box `i`: height of its bottom face above the table, m.
    pub base_z_m: [f64; TAP_MAX_BOXES],
    /// Pusher centre, world, m.
    pub pusher_m: [f64; 3],
    /// Pusher radius, m.
    pub pusher_radius_m: f64,
}

impl TapScene {
    /// The snapshot of `sim` (boxes past [`TAP_MAX_BOXES`] are left out).
    ///
    /// # Real-time
    /// No allocation.
    #[must_use]
    pub fn of(sim: &Sim, box_heights_m: &[f64]) -> Self {
        let mut s = Self {
            stamp_ns: sim.time_ns(),
            count: sim.num_boxes().min(TAP_MAX_BOXES),
            ..Self::default()
        };
        for i in 0..s.count {
            s.poses[i] = sim.box_pose(i);
            let h = box_heights_m.get(i).copied().unwrap_or(0.0);
            s.base_z_m[i] = (sim.box_height_m(i) - 0.5 * h).max(0.0);
        }
        let p = sim.pusher_position_world();
        s.pusher_m = [p.x, p.y, p.z];
        s.pusher_radius_m = sim.pusher_radius_m();
        s
    }

    fn to_words(self, w: &mut [u64; WORDS]) {
        w[0] = self.stamp_ns;
        w[1] = self.count as u64;
        w[2] = 1;
        for i in 0..TAP_MAX_BOXES {
            let p = self.poses[i];
            w[3 + 4 * i] = p.x_m.to_bits();
            w[4 + 4 * i] = p.y_m.to_bits();
            w[5 + 4 * i] = p.theta_rad.to_bits();
            w[6 + 4 * i] = self.base_z_m[i].to_bits();
        }
        let o = 3 + 4 * TAP_MAX_BOXES;
        w[o] = self.pusher_m[0].to_bits();
        w[o + 1] = self.pusher_m[1].to_bits();
        w[o + 2] = self.pusher_m[2].to_bits();
        w[o + 3] = self.pusher_radius_m.to_bits();
    }

    fn from_words(w: &[u64; WORDS]) -> Option<Self> {
        if w[2] == 0 {
            return None;
        }
        let mut s = Self {
            stamp_ns: w[0],
            count: usize::try_from(w[1]).unwrap_or(0).min(TAP_MAX_BOXES),
            ..Self::default()
        };
        for i in 0..TAP_MAX_BOXES {
            s.poses[i] = PlanarPose::new(
                f64::from_bits(w[3 + 4 * i]),
                f64::from_bits(w[4 + 4 * i]),
                f64::from_bits(w[5 + 4 * i]),
            );
            s.base_z_m[i] = f64::from_bits(w[6 + 4 * i]);
        }
        let o = 3 + 4 * TAP_MAX_BOXES;
        s.pusher_m = [
            f64::from_bits(w[o]),
            f64::from_bits(w[o + 1]),
            f64::from_bits(w[o + 2]),
        ];
        s.pusher_radius_m = f64::from_bits(w[o + 3]);
        Some(s)
    }
}

#[derive(Debug)]
struct Cell {
    seq: AtomicU64,
    words: [AtomicU64; WORDS],
}

/// The writing end (one writer: the thread that steps the simulator).
#[derive(Debug)]
pub struct SceneTap {
    cell: Arc<Cell>,
    scratch: [u64; WORDS],
}

/// A reading end; clone it for more readers.
#[derive(Debug, Clone)]
pub struct SceneReader {
    cell: Arc<Cell>,
}

/// A tap and its first reader.
#[must_use]
pub fn scene_tap() -> (SceneTap, SceneReader) {
    let cell = Arc::new(Cell {
        seq: AtomicU64::new(0),
        words: std::array::from_fn(|_| AtomicU64::new(0)),
    });
    (
        SceneTap {
            cell: Arc::clone(&cell),
            scratch: [0; WORDS],
        },
        SceneReader { cell },
    )
}

impl SceneTap {
    /// Publishes `scene`.
    ///
    /// # Real-time
    /// Wait-free: no allocation, no lock, no syscall.
    pub fn write(&mut self, scene: &TapScene) {
        scene.to_words(&mut self.scratch);
        let c = &self.cell;
        let s = c.seq.load(Ordering::Relaxed);
        c.seq.store(s.wrapping_add(1), Ordering::Relaxed);
        fence(Ordering::Release);
        for (dst, src) in c.words.iter().zip(self.scratch.iter()) {
            dst.store(*src, Ordering::Relaxed);
        }
        c.seq.store(s.wrapping_add(2), Ordering::Release);
    }
}

impl SceneReader {
    /// The newest snapshot, `None` before the first write.
    #[must_use]
    pub fn read(&self) -> Option<TapScene> {
        let c = &self.cell;
        let mut w = [0u64; WORDS];
        loop {
            let s1 = c.seq.load(Ordering::Acquire);
            if s1 % 2 == 1 {
                std::hint::spin_loop();
                continue;
            }
            for (dst, src) in w.iter_mut().zip(c.words.iter()) {
                *dst = src.load(Ordering::Relaxed);
            }
            fence(Ordering::Acquire);
            if c.seq.load(Ordering::Relaxed) == s1 {
                return TapScene::from_words(&w);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_reader_sees_whole_snapshots_while_a_writer_hammers() {
        let (mut tap, reader) = scene_tap();
        assert!(reader.read().is_none());
        let writer = std::thread::spawn(move || {
            for k in 1..=200_000u64 {
                let mut s = TapScene {
                    stamp_ns: k,
                    count: 3,
                    ..TapScene::default()
                };
                // Every field derived from k: a torn read mixes two k.
                for i in 0..TAP_MAX_BOXES {
                    s.poses[i] = PlanarPose::new(k as f64, -(k as f64), 0.5 * k as f64);
                    s.base_z_m[i] = k as f64;
                }
                s.pusher_m = [k as f64; 3];
                s.pusher_radius_m = k as f64;
                tap.write(&s);
            }
        });
        let mut last = 0;
        let mut reads = 0u64;
        while !writer.is_finished() || reads == 0 {
            if let Some(s) = reader.read() {
                let k = s.stamp_ns as f64;
                assert!(s.stamp_ns >= last, "time went back");
                last = s.stamp_ns;
                for i in 0..TAP_MAX_BOXES {
                    assert_eq!(s.poses[i], PlanarPose::new(k, -k, 0.5 * k));
                    assert_eq!(s.base_z_m[i], k);
                }
                assert_eq!(s.pusher_m, [k; 3]);
                assert_eq!(s.count, 3);
                reads += 1;
            }
        }
        writer.join().unwrap();
        assert_eq!(reader.read().unwrap().stamp_ns, 200_000);
    }
}
