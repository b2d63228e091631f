//! Mask → contour: the outer boundary of a binary event mask, as Shape-In stores it.
//!
//! Files that store only masks (no `events/contour`) need their contours traced before
//! features can be computed (SCIENCE §2). The features depend on the *sequence* of
//! vertices, not only the vertex set (`area_msd` is the shoelace area of the raw
//! contour, which revisits pixels at one-pixel necks), so this module reproduces the
//! exact order Shape-In (OpenCV `findContours`, `CHAIN_APPROX_NONE`) writes:
//!
//! * Suzuki–Abe outer border following, 8-connected, on pixel centres;
//! * start at the blob's first pixel in raster order (top row, leftmost pixel);
//! * the first step is the first foreground neighbour found *counter-clockwise on
//!   screen* (y down) after the one found first clockwise from the west neighbour;
//!   the walk runs counter-clockwise on screen (down the left side first);
//! * stop when the walk is back at the start pixel about to repeat its first step
//!   (Suzuki's criterion, which handles one-pixel necks that Jacob's criterion also
//!   handles); the start pixel is not repeated at the end.
//!
//! Checked against every stored contour of `mask_contour_reference.rtdc` (identical
//! sequences) and the stored `area_msd` of `calibration_beads.rtdc`
//! (`tests/it/real_files.rs`).
//!
//! With several blobs the largest (8-connected pixel count; ties: first in raster
//! order) is traced and the others are counted. Holes are ignored (only the outer
//! border is followed). Pixels outside the image count as background, so blobs
//! touching the border are traced along the image edge.
//!
//! [`Tracer`] keeps the scratch buffers (the runs of set pixels and a union–find
//! forest over their labels), so tracing one event after another allocates nothing
//! once the buffers have grown to the frame's runs and `out` to the longest contour.

use crate::geometry::Point;

/// What [`Tracer::trace`] found besides the contour.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TraceInfo {
    /// The first vertex of the contour (the traced blob's first pixel in raster order).
    pub start: Point,
    /// Pixel count of the traced (largest) blob, 8-connected, holes not included.
    pub blob_pixels: usize,
    /// Number of other 8-connected blobs in the mask (not traced).
    pub other_blobs: usize,
    /// Number of contour vertices written (pixels at one-pixel necks appear twice).
    pub len: usize,
}

/// Why a mask gives no contour.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum TraceError {
    /// No nonzero pixel.
    #[error("mask is empty (no nonzero pixel)")]
    Empty,
    /// `mask.len() != width * height`.
    #[error(
        "mask buffer has {found} bytes, expected width {width} × height {height} = {expected}"
    )]
    BufferSize {
        width: usize,
        height: usize,
        expected: usize,
        found: usize,
    },
    /// The frame is too large for `i32` pixel coordinates or overflows `usize`.
    #[error("mask size {width} × {height} is too large")]
    TooLarge { width: usize, height: usize },
}

/// Neighbour offsets, index increasing counter-clockwise on screen (y down):
/// E, NE, N, NW, W, SW, S, SE.
const DIRS: [(i32, i32); 8] = [
    (1, 0),
    (1, -1),
    (0, -1),
    (-1, -1),
    (-1, 0),
    (-1, 1),
    (0, 1),
    (1, 1),
];

/// Mask tracer with reusable scratch buffers.
#[derive(Debug, Default, Clone)]
pub struct Tracer {
    /// Runs of set pixels, row by row, left to right.
    runs: Vec<Run>,
    /// Union–find forest over run labels (a label is made by a run that touches no
    /// run of the row above); `parent[l] == l` for a root.
    parent: Vec<u32>,
    /// Pixel index of each label's first run (its creating run).
    first: Vec<u32>,
    /// Pixel count per root label.
    count: Vec<u32>,
}

/// A horizontal run of set pixels: columns `x0..x1` of one row, and its label.
#[derive(Debug, Clone, Copy)]
struct Run {
    x0: u32,
    x1: u32,
    label: u32,
}

impl Tracer {
    pub fn new() -> Self {
        Self::default()
    }

    /// Pre-sizes the scratch for frames of up to `width × height` pixels.
    pub fn with_frame(width: usize, height: usize) -> Self {
        // A row of `width` pixels holds at most `width / 2 + 1` runs; every label is
        // made by a run.
        let runs = (width / 2 + 1).saturating_mul(height);
        Tracer {
            runs: Vec::with_capacity(runs),
            parent: Vec::with_capacity(runs),
            first: Vec::with_capacity(runs),
            count: Vec::with_capacity(runs),
        }
    }

    /// Traces the outer boundary of the largest blob of `mask` into `out` (cleared
    /// first). `mask` is row-major, `height` rows of `width` bytes, nonzero = inside;
    /// `x` is the column, `y` the row.
    ///
    /// # Errors
    /// [`TraceError::BufferSize`] if `mask.len() != width·height`,
    /// [`TraceError::TooLarge`] if coordinates do not fit `i32`,
    /// [`TraceError::Empty`] if no pixel is set. `out` is left empty on error.
    pub fn trace(
        &mut self,
        mask: &[u8],
        width: usize,
        height: usize,
        out: &mut Vec<Point>,
    ) -> Result<TraceInfo, TraceError> {
        out.clear();
        let n = width
            .checked_mul(height)
            .ok_or(TraceError::TooLarge { width, height })?;
        if width > i32::MAX as usize / 2 || height > i32::MAX as usize / 2 || n > u32::MAX as usize
        {
            return Err(TraceError::TooLarge { width, height });
        }
        if mask.len() != n {
            return Err(TraceError::BufferSize {
                width,
                height,
                expected: n,
                found: mask.len(),
            });
        }
        let (start_idx, blob_pixels, blobs) = self.largest_blob(mask, width);
        if blobs == 0 {
            return Err(TraceError::Empty);
        }
        let start = Point::new((start_idx % width) as i32, (start_idx / width) as i32);
        follow_outer_border(mask, width, height, start, out);
        Ok(TraceInfo {
            start,
            blob_pixels,
            other_blobs: blobs - 1,
            len: out.len(),
        })
    }

    /// Labels the 8-connected blobs by runs: each row's runs of set pixels are
    /// joined (union–find) to the runs of the row above that touch them, diagonals
    /// included. Returns (raster-first pixel index of the largest blob, its pixel
    /// count, number of blobs); `mask.len()` is a multiple of `width`.
    ///
    /// The work is per run, not per pixel and neighbour as in a flood fill: a vesicle
    /// mask has a few runs per row. Tracing an 80 × 250 mask (criterion
    /// `trace_mask_80x250`, border following included) went from 58 µs with the flood
    /// fill to 19 µs, and from 12.5 to 2.5 µs (one run) when the runs were found eight
    /// bytes at a time ([`next_set`], [`next_clear`]) instead of byte by byte. The
    /// result is the flood fill's (a property test checks it against one).
    fn largest_blob(&mut self, mask: &[u8], width: usize) -> (usize, usize, usize) {
        self.runs.clear();
        self.parent.clear();
        self.first.clear();
        if width == 0 {
            return (0, 0, 0);
        }
        // Runs of the previous row: `prev..row_start`.
        let mut prev = 0usize;
        for (y, row) in mask.chunks_exact(width).enumerate() {
            let row_start = self.runs.len();
            let mut j = prev; // first run above that may touch the current one
            let mut x = 0usize;
            while let Some(x0) = next_set(row, x) {
                let x1 = next_clear(row, x0);
                x = x1;
                // A run above, columns p0..p1, touches x0..x1 (8-connected) when
                // p1 ≥ x0 and p0 ≤ x1.
                while j < row_start && (self.runs[j].x1 as usize) < x0 {
                    j += 1;
                }
                let mut label = u32::MAX;
                let mut k = j;
                while k < row_start && self.runs[k].x0 as usize <= x1 {
                    let l = find(&mut self.parent, self.runs[k].label);
                    label = if label == u32::MAX {
                        l
                    } else {
                        union(&mut self.parent, label, l)
                    };
                    k += 1;
                }
                if label == u32::MAX {
                    label = self.parent.len() as u32;
                    self.parent.push(label);
                    self.first.push((y * width + x0) as u32);
                }
                self.runs.push(Run {
                    x0: x0 as u32,
                    x1: x1 as u32,
                    label,
                });
            }
            prev = row_start;
        }
        self.count.clear();
        self.count.resize(self.parent.len(), 0);
        for i in 0..self.runs.len() {
            let r = self.runs[i];
            let root = find(&mut self.parent, r.label) as usize;
            self.count[root] += r.x1 - r.x0;
        }
        // A root is its component's smallest label (unions keep the smaller one),
        // made by the component's raster-first run, and labels are made in raster
        // order: scanning roots by label breaks ties by raster order.
        let (mut best, mut best_count, mut blobs) = (0usize, 0u32, 0usize);
        for l in 0..self.parent.len() {
            if self.parent[l] as usize == l {
                blobs += 1;
                if self.count[l] > best_count {
                    best_count = self.count[l];
                    best = l;
                }
            }
        }
        if blobs == 0 {
            return (0, 0, 0);
        }
        (self.first[best] as usize, best_count as usize, blobs)
    }
}

/// The eight bytes of `row` from `i` as one word (byte `i` lowest).
#[inline(always)]
fn word(row: &[u8], i: usize) -> u64 {
    let mut b = [0u8; 8];
    b.copy_from_slice(&row[i..i + 8]);
    u64::from_le_bytes(b)
}

/// Index of the first nonzero byte of `row` at or after `from`, if any: eight bytes
/// at a time (a mask row is mostly background, and a byte-wise scan of it was most of
/// the labelling's time).
#[inline]
fn next_set(row: &[u8], from: usize) -> Option<usize> {
    let mut i = from;
    while i + 32 <= row.len() {
        if word(row, i) | word(row, i + 8) | word(row, i + 16) | word(row, i + 24) != 0 {
            break;
        }
        i += 32;
    }
    while i + 8 <= row.len() {
        let w = word(row, i);
        if w != 0 {
            return Some(i + (w.trailing_zeros() / 8) as usize);
        }
        i += 8;
    }
    row[i..].iter().position(|&v| v != 0).map(|o| i + o)
}

/// Index of the first zero byte of `row` at or after `from`, else `row.len()`: eight
/// bytes at a time. The lowest flagged byte of `(w − 0x01…01) & !w & 0x80…80` is the
/// lowest zero byte of `w` (a borrow only flags bytes above a zero byte).
#[inline]
fn next_clear(row: &[u8], from: usize) -> usize {
    const LO: u64 = 0x0101_0101_0101_0101;
    const HI: u64 = 0x8080_8080_8080_8080;
    let mut i = from;
    while i + 8 <= row.len() {
        let w = word(row, i);
        let z = w.wrapping_sub(LO) & !w & HI;
        if z != 0 {
            return i + (z.trailing_zeros() / 8) as usize;
        }
        i += 8;
    }
    row[i..]
        .iter()
        .position(|&v| v == 0)
        .map_or(row.len(), |o| i + o)
}

/// Root of `l`, halving the path on the way.
#[inline]
fn find(parent: &mut [u32], mut l: u32) -> u32 {
    while parent[l as usize] != l {
        let g = parent[parent[l as usize] as usize];
        parent[l as usize] = g;
        l = g;
    }
    l
}

/// Joins the trees of roots `a` and `b` under the smaller label; returns it.
#[inline]
fn union(parent: &mut [u32], a: u32, b: u32) -> u32 {
    let (lo, hi) = if a <= b { (a, b) } else { (b, a) };
    parent[hi as usize] = lo;
    lo
}

/// Convenience wrapper: traces with a fresh [`Tracer`] (allocates its scratch; use a
/// kept [`Tracer`] on the live path).
///
/// # Errors
/// As [`Tracer::trace`].
pub fn trace_outer_boundary(
    mask: &[u8],
    width: usize,
    height: usize,
    out: &mut Vec<Point>,
) -> Result<TraceInfo, TraceError> {
    Tracer::new().trace(mask, width, height, out)
}

#[inline]
fn is_set(mask: &[u8], width: usize, height: usize, p: Point, k: usize) -> bool {
    let (x, y) = (p.x + DIRS[k].0, p.y + DIRS[k].1);
    x >= 0
        && y >= 0
        && (x as usize) < width
        && (y as usize) < height
        && mask[y as usize * width + x as usize] != 0
}

#[inline]
fn step(p: Point, k: usize) -> Point {
    Point::new(p.x + DIRS[k].0, p.y + DIRS[k].1)
}

/// Direction index from `a` to its 8-neighbour `b`.
#[inline]
fn dir_of(a: Point, b: Point) -> usize {
    match (b.x - a.x, b.y - a.y) {
        (1, 0) => 0,
        (1, -1) => 1,
        (0, -1) => 2,
        (-1, -1) => 3,
        (-1, 0) => 4,
        (-1, 1) => 5,
        (0, 1) => 6,
        _ => 7,
    }
}

/// Suzuki–Abe outer border following from `start`, whose west neighbour is
/// background (it is the blob's raster-first pixel).
fn follow_outer_border(
    mask: &[u8],
    width: usize,
    height: usize,
    start: Point,
    out: &mut Vec<Point>,
) {
    out.push(start);
    // 3.1: clockwise on screen (decreasing index) from W, the first foreground neighbour.
    let mut first = None;
    for t in 0..8 {
        let k = (4 + 8 - t) % 8;
        if is_set(mask, width, height, start, k) {
            first = Some(step(start, k));
            break;
        }
    }
    let Some(i1) = first else {
        return; // isolated pixel
    };
    // 3.2–3.5
    let (mut i2, mut i3) = (i1, start);
    loop {
        let d = dir_of(i3, i2);
        let mut i4 = i3;
        for t in 1..=8 {
            let k = (d + t) % 8;
            if is_set(mask, width, height, i3, k) {
                i4 = step(i3, k);
                break;
            }
        }
        if i4 == start && i3 == i1 {
            break;
        }
        out.push(i4);
        i2 = i3;
        i3 = i4;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::shoelace_area;
    use proptest::prelude::*;

    fn mask_from(rows: &[&str]) -> (Vec<u8>, usize, usize) {
        let h = rows.len();
        let w = rows[0].len();
        let mut m = Vec::with_capacity(w * h);
        for r in rows {
            assert_eq!(r.len(), w);
            m.extend(r.bytes().map(|b| if b == b'#' { 255 } else { 0 }));
        }
        (m, w, h)
    }

    fn pts(v: &[(i32, i32)]) -> Vec<Point> {
        v.iter().map(|&(x, y)| Point::new(x, y)).collect()
    }

    fn trace(rows: &[&str]) -> (Vec<Point>, TraceInfo) {
        let (m, w, h) = mask_from(rows);
        let mut out = Vec::new();
        let info = trace_outer_boundary(&m, w, h, &mut out).unwrap();
        (out, info)
    }

    #[test]
    fn single_pixel() {
        let (c, info) = trace(&["...", ".#.", "..."]);
        assert_eq!(c, pts(&[(1, 1)]));
        assert_eq!(
            info,
            TraceInfo {
                start: Point::new(1, 1),
                blob_pixels: 1,
                other_blobs: 0,
                len: 1
            }
        );
    }

    #[test]
    fn two_by_two_block_runs_counter_clockwise_on_screen() {
        let (c, _) = trace(&["....", ".##.", ".##.", "...."]);
        // Start top-left, down the left side, along the bottom, up the right.
        assert_eq!(c, pts(&[(1, 1), (1, 2), (2, 2), (2, 1)]));
        assert_eq!(shoelace_area(&c), 1.0);
    }

    #[test]
    fn horizontal_and_vertical_lines_walk_out_and_back() {
        let (c, _) = trace(&["#####"]);
        assert_eq!(
            c,
            pts(&[
                (0, 0),
                (1, 0),
                (2, 0),
                (3, 0),
                (4, 0),
                (3, 0),
                (2, 0),
                (1, 0)
            ])
        );
        assert_eq!(shoelace_area(&c), 0.0);
        let (c, _) = trace(&["#", "#", "#"]);
        assert_eq!(c, pts(&[(0, 0), (0, 1), (0, 2), (0, 1)]));
        // Diagonal line.
        let (c, _) = trace(&["#..", ".#.", "..#"]);
        assert_eq!(c, pts(&[(0, 0), (1, 1), (2, 2), (1, 1)]));
    }

    #[test]
    fn ring_hole_is_ignored() {
        let (c, info) = trace(&["#####", "#...#", "#...#", "#...#", "#####"]);
        // The outer border of a 5×5 square ring: 16 pixels, each once; area 4·4.
        assert_eq!(c.len(), 16);
        assert_eq!(info.blob_pixels, 16);
        assert_eq!(shoelace_area(&c), 16.0);
        assert_eq!(c[0], Point::new(0, 0));
        assert_eq!(c[1], Point::new(0, 1));
        // Same contour as the filled square.
        let (f, _) = trace(&["#####", "#####", "#####", "#####", "#####"]);
        assert_eq!(c, f);
    }

    #[test]
    fn blob_on_the_border_is_traced_along_the_edge() {
        // A 3×2 block in the top-right corner of a 4×3 frame.
        let (c, info) = trace(&[".###", ".###", "...."]);
        assert_eq!(c, pts(&[(1, 0), (1, 1), (2, 1), (3, 1), (3, 0), (2, 0)]));
        assert_eq!(shoelace_area(&c), 2.0);
        assert_eq!(info.blob_pixels, 6);
        // The whole frame set.
        let (c, _) = trace(&["###", "###", "###"]);
        assert_eq!(
            c,
            pts(&[
                (0, 0),
                (0, 1),
                (0, 2),
                (1, 2),
                (2, 2),
                (2, 1),
                (2, 0),
                (1, 0)
            ])
        );
    }

    #[test]
    fn one_pixel_neck_is_visited_twice() {
        // Two 2×2 blocks joined diagonally through one pixel each: the neck pixels
        // appear twice, as in Shape-In contours.
        let (c, _) = trace(&["##...", "##...", "..#..", "...##", "...##"]);
        let mut d = c.clone();
        d.sort();
        d.dedup();
        assert_eq!(d.len(), 9);
        assert!(c.len() > d.len());
        assert_eq!(c.iter().filter(|&&p| p == Point::new(2, 2)).count(), 2);
    }

    #[test]
    fn largest_blob_is_traced_and_others_counted() {
        let (c, info) = trace(&["#....", ".....", "..###", "..###", "#...."]);
        assert_eq!(info.other_blobs, 2);
        assert_eq!(info.blob_pixels, 6);
        assert_eq!(c[0], Point::new(2, 2));
        // Ties: the first blob in raster order wins.
        let (c, info) = trace(&["#.#"]);
        assert_eq!((c, info.other_blobs), (pts(&[(0, 0)]), 1));
    }

    #[test]
    fn errors() {
        let mut out = vec![Point::new(9, 9)];
        assert_eq!(
            trace_outer_boundary(&[0; 12], 4, 3, &mut out),
            Err(TraceError::Empty)
        );
        assert!(out.is_empty());
        assert_eq!(
            trace_outer_boundary(&[0; 11], 4, 3, &mut out),
            Err(TraceError::BufferSize {
                width: 4,
                height: 3,
                expected: 12,
                found: 11
            })
        );
        assert!(matches!(
            trace_outer_boundary(&[], usize::MAX, 2, &mut out),
            Err(TraceError::TooLarge { .. })
        ));
        assert_eq!(
            trace_outer_boundary(&[], 0, 0, &mut out),
            Err(TraceError::Empty)
        );
    }

    #[test]
    fn no_allocation_after_warm_up() {
        let (m, w, h) = mask_from(&["......", ".####.", ".#..#.", ".####.", "......"]);
        let mut t = Tracer::with_frame(w, h);
        let mut out = Vec::with_capacity(64);
        t.trace(&m, w, h, &mut out).unwrap();
        let caps = |t: &Tracer, out: &Vec<Point>| {
            [
                t.runs.capacity(),
                t.parent.capacity(),
                t.first.capacity(),
                t.count.capacity(),
                out.capacity(),
            ]
        };
        let before = (caps(&t, &out), t.runs.as_ptr(), out.as_ptr());
        for _ in 0..10 {
            t.trace(&m, w, h, &mut out).unwrap();
        }
        assert_eq!(before, (caps(&t, &out), t.runs.as_ptr(), out.as_ptr()));
    }

    /// The flood fill the run labelling replaced, kept as its oracle: (raster-first
    /// pixel of the largest 8-connected blob, ties to the first in raster order, its
    /// pixel count, number of blobs).
    fn largest_blob_by_flood_fill(m: &[u8], w: usize, h: usize) -> (usize, usize, usize) {
        let mut seen = vec![false; m.len()];
        let (mut best, mut best_n, mut blobs) = (0, 0, 0);
        for seed in 0..m.len() {
            if m[seed] == 0 || seen[seed] {
                continue;
            }
            blobs += 1;
            seen[seed] = true;
            let (mut stack, mut n) = (vec![seed], 0);
            while let Some(p) = stack.pop() {
                n += 1;
                let (x, y) = ((p % w) as i64, (p / w) as i64);
                for &(dx, dy) in &DIRS {
                    let (qx, qy) = (x + dx as i64, y + dy as i64);
                    if qx >= 0 && qy >= 0 && qx < w as i64 && qy < h as i64 {
                        let q = qy as usize * w + qx as usize;
                        if m[q] != 0 && !seen[q] {
                            seen[q] = true;
                            stack.push(q);
                        }
                    }
                }
            }
            if n > best_n {
                (best, best_n) = (seed, n);
            }
        }
        (best, best_n, blobs)
    }

    #[test]
    fn runs_join_through_diagonals_and_u_shapes() {
        // A U whose arms meet only at the bottom row, a diagonal chain, a lone pixel.
        let (m, w, h) = mask_from(&[
            "#.#...#..",
            "#.#....#.",
            "###.....#",
            ".........",
            "....#....",
        ]);
        let mut t = Tracer::new();
        assert_eq!(t.largest_blob(&m, w), (0, 7, 3));
        assert_eq!(largest_blob_by_flood_fill(&m, w, h), (0, 7, 3));
        // Two blobs of equal size: the first in raster order wins.
        let (m, w, _) = mask_from(&["##..", "...#", "...#"]);
        assert_eq!(t.largest_blob(&m, w), (0, 2, 2));
    }

    fn is_boundary(m: &[u8], w: usize, h: usize, p: Point) -> bool {
        let (x, y) = (p.x as i64, p.y as i64);
        if x < 0 || y < 0 || x >= w as i64 || y >= h as i64 || m[y as usize * w + x as usize] == 0 {
            return false;
        }
        [(1, 0), (-1, 0), (0, 1), (0, -1)]
            .iter()
            .any(|&(dx, dy): &(i64, i64)| {
                let (qx, qy) = (x + dx, y + dy);
                qx < 0
                    || qy < 0
                    || qx >= w as i64
                    || qy >= h as i64
                    || m[qy as usize * w + qx as usize] == 0
            })
    }

    /// Pixels of the 8-connected blob containing `start` that have a 4-neighbour in
    /// the 4-connected background component of the outside (frame padded by one).
    fn outer_border_set(m: &[u8], w: usize, h: usize, start: Point) -> Vec<Point> {
        let (pw, ph) = (w as i64 + 2, h as i64 + 2);
        let fg = |x: i64, y: i64| {
            x >= 0 && y >= 0 && x < w as i64 && y < h as i64 && m[y as usize * w + x as usize] != 0
        };
        // Outer background, in padded coordinates (x+1, y+1).
        let mut outside = vec![false; (pw * ph) as usize];
        let mut todo = vec![(-1i64, -1i64)];
        outside[0] = true;
        while let Some((x, y)) = todo.pop() {
            for (dx, dy) in [(1, 0), (-1, 0), (0, 1), (0, -1)] {
                let (qx, qy) = (x + dx, y + dy);
                if qx < -1 || qy < -1 || qx > w as i64 || qy > h as i64 || fg(qx, qy) {
                    continue;
                }
                let i = ((qy + 1) * pw + qx + 1) as usize;
                if !outside[i] {
                    outside[i] = true;
                    todo.push((qx, qy));
                }
            }
        }
        let mut blob = vec![false; w * h];
        let mut todo = vec![(start.x as i64, start.y as i64)];
        blob[start.y as usize * w + start.x as usize] = true;
        let mut res = Vec::new();
        while let Some((x, y)) = todo.pop() {
            if [(1, 0), (-1, 0), (0, 1), (0, -1)]
                .iter()
                .any(|&(dx, dy)| outside[((y + dy + 1) * pw + x + dx + 1) as usize])
            {
                res.push(Point::new(x as i32, y as i32));
            }
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let (qx, qy) = (x + dx, y + dy);
                    if fg(qx, qy) && !blob[qy as usize * w + qx as usize] {
                        blob[qy as usize * w + qx as usize] = true;
                        todo.push((qx, qy));
                    }
                }
            }
        }
        res.sort();
        res
    }

    /// A `w × h` mask whose pixels are `on` with probability `density`, else 0.
    fn random_mask(w: usize, h: usize, density: f64, seed: u64, on: u8) -> Vec<u8> {
        let mut rng = crate::rng::Rng::new(seed);
        (0..w * h)
            .map(|_| if rng.uniform() < density { on } else { 0 })
            .collect()
    }

    proptest! {
        /// The word-wise scans find what a byte-wise scan finds, for rows of any
        /// length (the 32- and 8-byte loops and the tail), any start and any nonzero
        /// values (0x01 and 0x80 are the borrow trick's edge cases).
        #[test]
        fn word_scans_are_the_byte_scans(
            row in prop::collection::vec(prop::sample::select(vec![0u8, 0, 0, 1, 0x7f, 0x80, 0xff, 3]), 0..100),
            from in 0usize..101,
        ) {
            let from = from.min(row.len());
            prop_assert_eq!(next_set(&row, from), row[from..].iter().position(|&v| v != 0).map(|o| from + o));
            prop_assert_eq!(
                next_clear(&row, from),
                row[from..].iter().position(|&v| v == 0).map_or(row.len(), |o| from + o)
            );
        }

        #[test]
        fn run_labelling_finds_the_flood_fills_largest_blob(
            w in 1usize..40, h in 1usize..30, density in 0.02f64..0.98, seed in any::<u64>(),
        ) {
            let m = random_mask(w, h, density, seed, 1);
            let mut t = Tracer::new();
            prop_assert_eq!(t.largest_blob(&m, w), largest_blob_by_flood_fill(&m, w, h));
            // The scratch is reused: a second, different mask on the same tracer.
            let m2: Vec<u8> = m.iter().rev().copied().collect();
            prop_assert_eq!(t.largest_blob(&m2, w), largest_blob_by_flood_fill(&m2, w, h));
        }

        /// Traced contours occupy every column they span, the case the column hull's
        /// chord skip is for: its hull equals the sorting hull's.
        #[test]
        fn hull_of_a_traced_contour_equals_the_sorted_hull(
            w in 1usize..40, h in 1usize..30, density in 0.3f64..0.98, seed in any::<u64>(),
        ) {
            let m = random_mask(w, h, density, seed, 1);
            let mut out = Vec::new();
            if Tracer::new().trace(&m, w, h, &mut out).is_ok() {
                let (mut s, mut a, mut b) = (Vec::new(), Vec::new(), Vec::new());
                crate::geometry::convex_hull(&out, &mut s, &mut a);
                crate::geometry::convex_hull_sorted(&out, &mut s, &mut b);
                prop_assert_eq!(a, b);
            }
        }

        #[test]
        fn random_masks_trace_boundary_pixels_8_connected(
            w in 1usize..24, h in 1usize..24, density in 0.05f64..0.95, seed in any::<u64>(),
        ) {
            let m = random_mask(w, h, density, seed, 255);
            let mut out = Vec::new();
            let mut t = Tracer::new();
            match t.trace(&m, w, h, &mut out) {
                Err(TraceError::Empty) => prop_assert!(m.iter().all(|&v| v == 0)),
                Err(e) => prop_assert!(false, "unexpected {e}"),
                Ok(info) => {
                    prop_assert_eq!(info.len, out.len());
                    prop_assert!(!out.is_empty());
                    for &p in &out {
                        prop_assert!(is_boundary(&m, w, h, p), "{p:?} is not a boundary pixel");
                    }
                    let n = out.len();
                    for i in 0..n {
                        let (a, b) = (out[i], out[(i + 1) % n]);
                        prop_assert!((a.x - b.x).abs() <= 1 && (a.y - b.y).abs() <= 1, "{a:?} -> {b:?}");
                        if n > 1 { prop_assert!(a != b, "repeated vertex {a:?}"); }
                    }
                    prop_assert_eq!(out[0], info.start);
                    // Independent check: the vertex set is the set of the blob's pixels
                    // that touch (4-neighbour) the background connected to the outside.
                    let mut got = out.clone();
                    got.sort();
                    got.dedup();
                    prop_assert_eq!(got, outer_border_set(&m, w, h, info.start));
                }
            }
        }

        #[test]
        fn translation_keeps_the_sequence(
            w in 1usize..12, h in 1usize..12, seed in any::<u64>(), dx in 0usize..5, dy in 0usize..5,
        ) {
            let mut rng = crate::rng::Rng::new(seed);
            let m: Vec<u8> = (0..w * h).map(|_| if rng.uniform() < 0.6 { 1 } else { 0 }).collect();
            let (w2, h2) = (w + dx + 2, h + dy + 3);
            let mut m2 = vec![0u8; w2 * h2];
            for y in 0..h {
                for x in 0..w {
                    m2[(y + dy) * w2 + x + dx] = m[y * w + x];
                }
            }
            let (mut a, mut b) = (Vec::new(), Vec::new());
            let mut t = Tracer::new();
            if t.trace(&m, w, h, &mut a).is_ok() {
                t.trace(&m2, w2, h2, &mut b).unwrap();
                let shifted: Vec<Point> = a.iter().map(|p| Point::new(p.x + dx as i32, p.y + dy as i32)).collect();
                prop_assert_eq!(shifted, b);
            }
        }
    }
}
