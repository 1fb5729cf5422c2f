//! Blobs of a binary mask as runs: each row's spans of set pixels, joined across rows by
//! union-find over the runs (8-connected). A frame of a few boxes holds a few hundred runs, so
//! this costs one pass over the mask's bytes, where labelling every pixel
//! ([`imageproc::region_labelling::connected_components`]) builds a union-find forest of the
//! whole frame.
//!
//! The buffers are kept between frames: after the first frame of a size, labelling allocates
//! nothing.

/// One span of set pixels: row `y`, columns `x0..=x1`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Run {
    y: u32,
    x0: u32,
    x1: u32,
}

/// The runs of a mask and their 8-connected blobs, with buffers reused between calls.
#[derive(Debug, Clone, Default)]
pub(crate) struct RunLabeller {
    runs: Vec<Run>,
    parent: Vec<u32>,
    /// Blob index per root run, `u32::MAX` before the blob is seen.
    blob_of_root: Vec<u32>,
}

impl RunLabeller {
    /// Bounding boxes `[x0, y0, x1, y1]` (inclusive) of the 8-connected blobs of the nonzero
    /// pixels of `mask` (`width` bytes a row), in the raster order of each blob's first pixel.
    /// `boxes` is cleared first.
    pub(crate) fn blob_boxes(&mut self, mask: &[u8], width: usize, boxes: &mut Vec<[i64; 4]>) {
        boxes.clear();
        self.runs.clear();
        self.parent.clear();
        if width == 0 {
            return;
        }
        let mut prev = 0..0;
        for (y, row) in mask.chunks_exact(width).enumerate() {
            let start = self.runs.len();
            push_runs(row, y as u32, &mut self.runs);
            for i in start..self.runs.len() {
                self.parent.push(i as u32);
            }
            self.join_rows(prev.clone(), start..self.runs.len());
            prev = start..self.runs.len();
        }
        self.blob_of_root.clear();
        self.blob_of_root.resize(self.runs.len(), u32::MAX);
        for i in 0..self.runs.len() {
            let root = self.find(i as u32) as usize;
            let r = self.runs[i];
            let (x0, x1, y) = (i64::from(r.x0), i64::from(r.x1), i64::from(r.y));
            if self.blob_of_root[root] == u32::MAX {
                // Runs are in raster order: a blob's first run holds its first pixel.
                self.blob_of_root[root] = boxes.len() as u32;
                boxes.push([x0, y, x1, y]);
            } else {
                let b = &mut boxes[self.blob_of_root[root] as usize];
                *b = [b[0].min(x0), b[1].min(y), b[2].max(x1), b[3].max(y)];
            }
        }
    }

    /// Labels of the blobs of the nonzero pixels in the window `[x0, y0, w, h]` of `mask`
    /// (`stride` bytes a row), 8-connected when `eight`, else 4-connected, into `labels`
    /// (`w * h`, row by row): 0 on the background, blobs numbered from 1 in the raster order of
    /// their first pixel, as imageproc's `connected_components` numbers them.
    pub(crate) fn label_window(
        &mut self,
        mask: &[u8],
        stride: usize,
        [x0, y0, w, h]: [usize; 4],
        eight: bool,
        labels: &mut Vec<u32>,
    ) {
        labels.clear();
        labels.resize(w * h, 0);
        self.runs.clear();
        self.parent.clear();
        let mut prev = 0..0;
        for y in 0..h {
            let row = &mask[(y0 + y) * stride + x0..(y0 + y) * stride + x0 + w];
            let start = self.runs.len();
            push_runs(row, y as u32, &mut self.runs);
            for i in start..self.runs.len() {
                self.parent.push(i as u32);
            }
            self.join(prev.clone(), start..self.runs.len(), u32::from(eight));
            prev = start..self.runs.len();
        }
        self.blob_of_root.clear();
        self.blob_of_root.resize(self.runs.len(), u32::MAX);
        let mut next = 1;
        for i in 0..self.runs.len() {
            let root = self.find(i as u32) as usize;
            if self.blob_of_root[root] == u32::MAX {
                self.blob_of_root[root] = next;
                next += 1;
            }
            let r = self.runs[i];
            let row = r.y as usize * w;
            labels[row + r.x0 as usize..=row + r.x1 as usize].fill(self.blob_of_root[root]);
        }
    }

    /// Unions each run of the row `cur` with the runs of the row above (`prev`) it touches,
    /// diagonals included.
    fn join_rows(&mut self, prev: std::ops::Range<usize>, cur: std::ops::Range<usize>) {
        self.join(prev, cur, 1);
    }

    /// Unions each run of the row `cur` with the runs of the row above (`prev`) that overlap it
    /// or, with `reach` 1, touch it diagonally (8-connected; 4-connected with `reach` 0).
    fn join(&mut self, prev: std::ops::Range<usize>, cur: std::ops::Range<usize>, reach: u32) {
        let (mut i, mut j) = (prev.start, cur.start);
        while i < prev.end && j < cur.end {
            let (a, b) = (self.runs[i], self.runs[j]);
            if a.y + 1 == b.y && a.x0 <= b.x1 + reach && b.x0 <= a.x1 + reach {
                self.union(i as u32, j as u32);
            }
            // Advance the run that ends first; the other may touch the next one as well.
            if a.x1 < b.x1 {
                i += 1;
            } else {
                j += 1;
            }
        }
    }

    fn find(&mut self, mut i: u32) -> u32 {
        while self.parent[i as usize] != i {
            let p = self.parent[i as usize];
            self.parent[i as usize] = self.parent[p as usize];
            i = p;
        }
        i
    }

    fn union(&mut self, a: u32, b: u32) {
        let (ra, rb) = (self.find(a), self.find(b));
        if ra != rb {
            // The earlier run stays the root.
            let (lo, hi) = if ra < rb { (ra, rb) } else { (rb, ra) };
            self.parent[hi as usize] = lo;
        }
    }
}

/// Appends the runs of nonzero bytes of `row` (row `y`). Aligned words of eight zero bytes are
/// skipped whole: empty table makes up most of a frame.
fn push_runs(row: &[u8], y: u32, runs: &mut Vec<Run>) {
    let n = row.len();
    let mut x = 0;
    while x < n {
        if x % 8 == 0 && x + 8 <= n && u64::from_ne_bytes(word(row, x)) == 0 {
            x += 8;
            continue;
        }
        if row[x] == 0 {
            x += 1;
            continue;
        }
        let x0 = x;
        while x < n && row[x] != 0 {
            x += 1;
        }
        runs.push(Run {
            y,
            x0: x0 as u32,
            x1: (x - 1) as u32,
        });
    }
}

fn word(row: &[u8], x: usize) -> [u8; 8] {
    let mut w = [0u8; 8];
    w.copy_from_slice(&row[x..x + 8]);
    w
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::GrayImage;
    use imageproc::region_labelling::{Connectivity, connected_components};

    /// The reference: imageproc's labels, boxes in the order of each label's first pixel.
    fn reference(mask: &GrayImage) -> Vec<[i64; 4]> {
        let labels = connected_components(mask, Connectivity::Eight, image::Luma([0u8]));
        let mut order: Vec<u32> = Vec::new();
        let mut boxes: Vec<[i64; 4]> = Vec::new();
        for (x, y, l) in labels.enumerate_pixels() {
            if l[0] == 0 {
                continue;
            }
            let (x, y) = (i64::from(x), i64::from(y));
            match order.iter().position(|&k| k == l[0]) {
                Some(k) => {
                    let b = &mut boxes[k];
                    *b = [b[0].min(x), b[1].min(y), b[2].max(x), b[3].max(y)];
                }
                None => {
                    order.push(l[0]);
                    boxes.push([x, y, x, y]);
                }
            }
        }
        boxes
    }

    /// A `w x h` mask whose pixels are set with a density drawn from `rng`.
    fn random_mask(rng: &mut slp_hal::math::SplitMix64, w: u32, h: u32) -> GrayImage {
        let density = rng.next_u64() % 100;
        GrayImage::from_fn(w, h, |_, _| {
            image::Luma([if rng.next_u64() % 100 < density {
                255
            } else {
                0
            }])
        })
    }

    #[test]
    fn blob_boxes_match_imageproc_labelling_on_random_masks() {
        let mut rng = slp_hal::math::SplitMix64::new(7);
        let mut lab = RunLabeller::default();
        let mut boxes = Vec::new();
        for case in 0..200 {
            // imageproc's labelling indexes past its forest on a 1 x 1 mask that is set.
            let (w, h) = (
                2 + (rng.next_u64() % 40) as u32,
                1 + (rng.next_u64() % 30) as u32,
            );
            let mask = random_mask(&mut rng, w, h);
            lab.blob_boxes(mask.as_raw(), w as usize, &mut boxes);
            assert_eq!(boxes, reference(&mask), "case {case} ({w} x {h})");
        }
    }

    #[test]
    fn window_labels_match_imageproc_labelling() {
        let mut rng = slp_hal::math::SplitMix64::new(11);
        let mut lab = RunLabeller::default();
        let mut labels = Vec::new();
        for case in 0..200 {
            let (w, h) = (
                2 + (rng.next_u64() % 40) as u32,
                2 + (rng.next_u64() % 30) as u32,
            );
            let mask = random_mask(&mut rng, w, h);
            let x0 = (rng.next_u64() % u64::from(w - 1)) as u32;
            let y0 = (rng.next_u64() % u64::from(h - 1)) as u32;
            let (ww, wh) = (w - x0, h - y0);
            let crop = image::imageops::crop_imm(&mask, x0, y0, ww, wh).to_image();
            for (eight, conn) in [(true, Connectivity::Eight), (false, Connectivity::Four)] {
                let win = [x0 as usize, y0 as usize, ww as usize, wh as usize];
                lab.label_window(mask.as_raw(), w as usize, win, eight, &mut labels);
                let want = connected_components(&crop, conn, image::Luma([0u8]));
                assert_eq!(labels, want.into_raw(), "case {case}, 8-connected {eight}");
            }
        }
    }

    #[test]
    fn an_empty_mask_has_no_blobs() {
        let mut lab = RunLabeller::default();
        let mut boxes = vec![[0; 4]];
        lab.blob_boxes(&[0; 64], 16, &mut boxes);
        assert!(boxes.is_empty());
        lab.blob_boxes(&[], 0, &mut boxes);
        assert!(boxes.is_empty());
    }
}
