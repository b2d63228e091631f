//! Plane geometry on integer pixel contours: shoelace area, convex hull, perimeter,
//! centroid.
//!
//! A contour is a closed polygon of pixel centres (`x` along the flow, `y` across), as
//! the acquisition software traces it (SCIENCE §1). Everything here is pure and
//! allocation-free: the convex hull writes into a caller-owned buffer, so the live
//! path can reuse one buffer for every event.
//!
//! Mask tracing (masks → contours) lives in [`crate::trace`].

use crate::simd::avx2_dispatch;

/// One contour vertex: the centre of a boundary pixel, in pixel units.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub struct Point {
    pub x: i32,
    pub y: i32,
}

impl Point {
    pub const fn new(x: i32, y: i32) -> Self {
        Point { x, y }
    }
}

/// Twice the signed area of a closed polygon (positive for counter-clockwise in a
/// y-up frame). Exact for any `i32` coordinates and any length: each term is below
/// 2⁶³ in magnitude and the sum is kept in `i128` (an `i64` sum overflows for far
/// apart points, found by fuzzing).
pub fn signed_area2(poly: &[Point]) -> i128 {
    let n = poly.len();
    if n < 3 {
        return 0;
    }
    let mut s: i128 = 0;
    let mut prev = poly[n - 1];
    for &p in poly {
        s += (prev.x as i64 * p.y as i64 - p.x as i64 * prev.y as i64) as i128;
        prev = p;
    }
    s
}

/// Shoelace area |Σ (xᵢ yᵢ₊₁ − xᵢ₊₁ yᵢ)| / 2 of a closed polygon, in px².
/// For a raw Shape-In contour this is the feature `area_msd` (not the pixel count).
pub fn shoelace_area(poly: &[Point]) -> f64 {
    signed_area2(poly).unsigned_abs() as f64 * 0.5
}

/// The bounding box of a closed polygon's vertices and twice its signed area
/// ([`signed_area2`]), as [`extent`] computes them together.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Extent {
    pub xmin: i32,
    pub xmax: i32,
    pub ymin: i32,
    pub ymax: i32,
    /// [`signed_area2`] of the polygon.
    pub area2: i128,
}

/// Spans below this (and fewer vertices than `EXTENT_MAX_POINTS`) keep the shoelace
/// sum of [`extent`] exact in `i64`.
const EXTENT_SMALL_SPAN: i64 = 1 << 20;
const EXTENT_MAX_POINTS: usize = 1 << 21;

avx2_dispatch! {
    /// [`Extent`] of `poly`: the bounding box, and the shoelace sum taken in `i64` on
    /// coordinates relative to the first vertex (the sum over a closed polygon does not
    /// change under translation). With both spans below 2²⁰ and fewer than 2²¹
    /// vertices every relative coordinate is below 2²⁰, every term below 2⁴¹ and every
    /// partial sum below 2⁶², so the sum is exact; otherwise the area is taken again
    /// with [`signed_area2`] (any `i32` coordinates).
    ///
    /// Two loops without a carried value but their sums, which the compiler vectorises
    /// (AVX2 build: the `simd` module): on a 1024-point contour 0.14 µs for the box and
    /// 0.56 µs for the area, against 0.49 and 1.29 µs for the box loop and
    /// [`signed_area2`] of the generic build (measured in one process, best of 9).
    pub fn extent / extent_avx2 / extent_generic(poly: &[Point]) -> Extent {
        let (mut xmin, mut xmax, mut ymin, mut ymax) = (i32::MAX, i32::MIN, i32::MAX, i32::MIN);
        for p in poly {
            xmin = xmin.min(p.x);
            xmax = xmax.max(p.x);
            ymin = ymin.min(p.y);
            ymax = ymax.max(p.y);
        }
        let small = (xmax as i64 - xmin as i64) < EXTENT_SMALL_SPAN
            && (ymax as i64 - ymin as i64) < EXTENT_SMALL_SPAN
            && poly.len() < EXTENT_MAX_POINTS;
        let area2 = if poly.len() < 3 {
            0
        } else if small {
            relative_area2(poly) as i128
        } else {
            signed_area2(poly)
        };
        Extent {
            xmin,
            xmax,
            ymin,
            ymax,
            area2,
        }
    }
}

/// The shoelace sum of `poly` (at least one vertex) on coordinates relative to its first
/// vertex, in wrapping `i64` arithmetic: exact under the bounds of [`extent`].
#[inline(always)]
fn relative_area2(poly: &[Point]) -> i64 {
    let o = poly[0];
    let rel = |p: Point| (p.x.wrapping_sub(o.x) as i64, p.y.wrapping_sub(o.y) as i64);
    let term = |a: Point, b: Point| {
        let ((ax, ay), (bx, by)) = (rel(a), rel(b));
        ax.wrapping_mul(by).wrapping_sub(bx.wrapping_mul(ay))
    };
    let mut s = term(poly[poly.len() - 1], poly[0]);
    for w in poly.windows(2) {
        s = s.wrapping_add(term(w[0], w[1]));
    }
    s
}

/// Length of the closed polygon (last vertex joined to the first), in px.
pub fn perimeter(poly: &[Point]) -> f64 {
    let n = poly.len();
    if n < 2 {
        return 0.0;
    }
    let mut s = 0.0;
    let mut prev = poly[n - 1];
    for &p in poly {
        // Differences in i64: an i32 difference overflows for far apart points.
        let dx = (p.x as i64 - prev.x as i64) as f64;
        let dy = (p.y as i64 - prev.y as i64) as f64;
        s += (dx * dx + dy * dy).sqrt();
        prev = p;
    }
    s
}

/// Area centroid of a closed polygon (px). `None` for a polygon of zero area.
pub fn centroid(poly: &[Point]) -> Option<(f64, f64)> {
    let n = poly.len();
    if n < 3 {
        return None;
    }
    // Centre on the first vertex: keeps the sums small and exact-ish in f64.
    let o = poly[0];
    let d = |q: Point| {
        (
            (q.x as i64 - o.x as i64) as f64,
            (q.y as i64 - o.y as i64) as f64,
        )
    };
    let (mut a2, mut cx, mut cy) = (0.0f64, 0.0f64, 0.0f64);
    // The previous vertex's coordinates are carried, not converted again.
    let (mut x0, mut y0) = d(poly[n - 1]);
    for &p in poly {
        let (x1, y1) = d(p);
        let c = x0 * y1 - x1 * y0;
        a2 += c;
        cx += (x0 + x1) * c;
        cy += (y0 + y1) * c;
        (x0, y0) = (x1, y1);
    }
    if a2 == 0.0 {
        return None;
    }
    Some((cx / (3.0 * a2) + o.x as f64, cy / (3.0 * a2) + o.y as f64))
}

/// Exact for any `i32` points: differences (< 2³²) in i64, products (< 2⁶⁴) in i128.
fn cross(o: Point, a: Point, b: Point) -> i128 {
    let d = |p: Point, q: Point| {
        (
            (p.x as i64 - q.x as i64) as i128,
            (p.y as i64 - q.y as i64) as i128,
        )
    };
    let ((ax, ay), (bx, by)) = (d(a, o), d(b, o));
    ax * by - ay * bx
}

/// [`cross`] in `i64`, exact when every coordinate is within ±2³⁰ (differences < 2³¹,
/// products < 2⁶², their difference < 2⁶³): the case of every camera contour.
#[inline]
fn cross_small(o: Point, a: Point, b: Point) -> i64 {
    let (ax, ay) = ((a.x - o.x) as i64, (a.y - o.y) as i64);
    let (bx, by) = ((b.x - o.x) as i64, (b.y - o.y) as i64);
    ax * by - ay * bx
}

/// Coordinates within this magnitude take the `i64` turn test.
const SMALL_COORD: i32 = 1 << 30;

/// Convex hull of `points`, written counter-clockwise into `hull` without repeated or
/// collinear vertices, starting at the lowest point of the leftmost column (the
/// smallest point in `(x, y)` order).
///
/// A contour spans few pixel columns for its length, so the hull is found from the
/// lowest and highest point of each column in O(n + width): every other point is a
/// convex combination of those two and never a hull vertex, and the columns come
/// sorted by x for free, so Andrew's monotone chain runs on them without a sort (3–5×
/// faster than sorting for 64–4096 points, `benches/pipeline.rs`). A column's point on
/// or beyond the chord of its neighbour columns' points is skipped before the chain's
/// turn tests (features 1.2–1.3× faster at 64–4096 points, same bench). Consecutive
/// points of one column update it once (features another ~1.1×). A point set spread
/// over more than `2n + 16` columns (no traced contour is) and one whose hull has
/// fewer than three vertices take [`convex_hull_sorted`], which gives the same hull
/// by sorting (a property test checks that they agree).
///
/// `scratch` holds the columns (or the sorted points); both buffers are cleared first
/// and only grow when a contour is longer than any before, so a caller that keeps them
/// does not allocate per event.
pub fn convex_hull(points: &[Point], scratch: &mut Vec<Point>, hull: &mut Vec<Point>) {
    convex_hull_in(points, &extent(points), scratch, hull);
}

/// [`convex_hull`] with the points' bounding box known (`ext`, from [`extent`]; its
/// area is not used).
pub fn convex_hull_in(
    points: &[Point],
    ext: &Extent,
    scratch: &mut Vec<Point>,
    hull: &mut Vec<Point>,
) {
    hull.clear();
    let (xmin, xmax) = (ext.xmin, ext.xmax);
    let (lo, hi) = (ext.xmin.min(ext.ymin), ext.xmax.max(ext.ymax));
    let span = xmax as i64 - xmin as i64 + 1;
    if points.len() < 3 || span > 2 * points.len() as i64 + 16 {
        return convex_hull_sorted(points, scratch, hull);
    }
    // Column c holds (lowest y, highest y) of x = xmin + c; empty columns keep
    // (i32::MAX, i32::MIN).
    scratch.clear();
    scratch.resize(span as usize, Point::new(i32::MAX, i32::MIN));
    // Consecutive points in one column (a traced contour's steep parts) are merged in
    // registers and their column updated once: updating it per point made each point
    // wait for the previous one's store.
    let mut col = |x: i32, y0: i32, y1: i32| {
        let c = &mut scratch[(x as i64 - xmin as i64) as usize];
        c.x = c.x.min(y0);
        c.y = c.y.max(y1);
    };
    let (mut x, mut y0, mut y1) = (points[0].x, points[0].y, points[0].y);
    for p in &points[1..] {
        if p.x == x {
            y0 = y0.min(p.y);
            y1 = y1.max(p.y);
        } else {
            col(x, y0, y1);
            (x, y0, y1) = (p.x, p.y, p.y);
        }
    }
    col(x, y0, y1);
    if lo > -SMALL_COORD && hi < SMALL_COORD {
        column_chain(scratch, xmin, hull, |o, a, b| cross_small(o, a, b) <= 0);
    } else {
        column_chain(scratch, xmin, hull, |o, a, b| cross(o, a, b) <= 0);
    }
    if hull.len() < 3 {
        convex_hull_sorted(points, scratch, hull);
    }
}

/// Andrew's monotone chain over per-column extremes (see [`convex_hull`]); `turns_cw`
/// is the pop test (clockwise or collinear).
#[inline]
fn column_chain(
    cols: &[Point],
    xmin: i32,
    hull: &mut Vec<Point>,
    turns_cw: impl Fn(Point, Point, Point) -> bool,
) {
    let at = |c: usize, y: i32| Point::new((xmin as i64 + c as i64) as i32, y);
    let push = |hull: &mut Vec<Point>, floor: usize, p: Point| {
        while hull.len() >= floor && turns_cw(hull[hull.len() - 2], hull[hull.len() - 1], p) {
            hull.pop();
        }
        hull.push(p);
    };
    let last = cols.len() - 1;
    // A column's point on or beyond the chord of its two neighbour columns' points
    // (`beyond(here, left, right)`) is no strict hull vertex of its chain: it is
    // skipped before the chain's turn tests (a traced contour's columns are all
    // occupied, and most of their points lie on such chords).
    let skip = |c: usize, beyond: fn(i64, i64, i64) -> bool, pick: fn(Point) -> i32| {
        c > 0 && c < last && {
            let (l, m, r) = (cols[c - 1], cols[c], cols[c + 1]);
            l.x != i32::MAX
                && r.x != i32::MAX
                && beyond(pick(m) as i64, pick(l) as i64, pick(r) as i64)
        }
    };
    // Lower hull: the lowest point of each column, left to right, then the top of the
    // last column (the sorted order's last point).
    for (c, col) in cols.iter().enumerate() {
        if col.x != i32::MAX && !skip(c, |m, l, r| 2 * m >= l + r, |p| p.x) {
            push(hull, 2, at(c, col.x));
        }
    }
    if cols[last].y != cols[last].x {
        push(hull, 2, at(last, cols[last].y));
    }
    // Upper hull: the highest point of each column, right to left (the last column's
    // top is already there), back to the first point.
    let floor = hull.len() + 1;
    for c in (0..last).rev() {
        let col = cols[c];
        if col.x != i32::MAX
            && (c > 0 || col.y != col.x)
            && !skip(c, |m, l, r| 2 * m <= l + r, |p| p.y)
        {
            push(hull, floor, at(c, col.y));
        }
    }
    push(hull, floor, at(0, cols[0].x));
    hull.pop(); // the first point is repeated at the end
}

/// Convex hull by Andrew's monotone chain on a sorted, de-duplicated copy of the points
/// (in `scratch`): the same hull as [`convex_hull`] in O(n log n) for any point set.
pub fn convex_hull_sorted(points: &[Point], scratch: &mut Vec<Point>, hull: &mut Vec<Point>) {
    scratch.clear();
    scratch.extend_from_slice(points);
    scratch.sort_unstable();
    scratch.dedup();
    hull.clear();
    let n = scratch.len();
    if n < 3 {
        hull.extend_from_slice(scratch);
        return;
    }
    // Lower hull.
    for &p in scratch.iter() {
        while hull.len() >= 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0 {
            hull.pop();
        }
        hull.push(p);
    }
    // Upper hull.
    let lower_len = hull.len() + 1;
    for &p in scratch.iter().rev().skip(1) {
        while hull.len() >= lower_len && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0 {
            hull.pop();
        }
        hull.push(p);
    }
    hull.pop(); // the first point is repeated at the end
}

/// Number of distinct points in a contour (needs a scratch buffer, no allocation once
/// it is large enough).
pub fn distinct_count(points: &[Point], scratch: &mut Vec<Point>) -> usize {
    scratch.clear();
    scratch.extend_from_slice(points);
    scratch.sort_unstable();
    scratch.dedup();
    scratch.len()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn pts(v: &[(i32, i32)]) -> Vec<Point> {
        v.iter().map(|&(x, y)| Point::new(x, y)).collect()
    }

    #[test]
    fn unit_square_closed_forms() {
        let sq = pts(&[(0, 0), (4, 0), (4, 3), (0, 3)]);
        assert_eq!(shoelace_area(&sq), 12.0);
        assert_eq!(perimeter(&sq), 14.0);
        assert_eq!(centroid(&sq), Some((2.0, 1.5)));
        // Clockwise order gives the same unsigned area.
        let mut cw = sq.clone();
        cw.reverse();
        assert_eq!(shoelace_area(&cw), 12.0);
        assert_eq!(signed_area2(&cw), -signed_area2(&sq));
    }

    #[test]
    fn hull_drops_interior_collinear_and_duplicates() {
        let p = pts(&[
            (0, 0),
            (2, 0),
            (4, 0),
            (4, 4),
            (2, 2),
            (0, 4),
            (0, 4),
            (1, 1),
        ]);
        let (mut s, mut h) = (Vec::new(), Vec::new());
        convex_hull(&p, &mut s, &mut h);
        assert_eq!(h, pts(&[(0, 0), (4, 0), (4, 4), (0, 4)]));
        assert_eq!(shoelace_area(&h), 16.0);
        assert!(signed_area2(&h) > 0, "counter-clockwise");
    }

    #[test]
    fn degenerate_hulls() {
        let (mut s, mut h) = (Vec::new(), Vec::new());
        convex_hull(&pts(&[(1, 1), (1, 1)]), &mut s, &mut h);
        assert_eq!(h.len(), 1);
        convex_hull(&pts(&[(0, 0), (1, 1), (2, 2), (3, 3)]), &mut s, &mut h);
        assert!(h.len() < 3 || shoelace_area(&h) == 0.0);
        assert_eq!(centroid(&pts(&[(0, 0), (1, 1), (2, 2)])), None);
    }

    proptest! {
        /// Every point lies inside or on the (counter-clockwise) hull.
        #[test]
        fn hull_contains_all_points(v in prop::collection::vec((-50i32..50, -50i32..50), 3..60)) {
            let p = pts(&v);
            let (mut s, mut h) = (Vec::new(), Vec::new());
            convex_hull(&p, &mut s, &mut h);
            if h.len() >= 3 {
                for &q in &p {
                    for i in 0..h.len() {
                        let a = h[i];
                        let b = h[(i + 1) % h.len()];
                        prop_assert!(cross(a, b, q) >= 0);
                    }
                }
            }
        }

        /// The column hull is the sorted hull, vertex for vertex, for dense contours,
        /// sparse point sets (the sorted fallback) and huge coordinates (the i128 test).
        #[test]
        fn column_hull_equals_sorted_hull(
            v in prop::collection::vec((-30i32..30, -30i32..30), 0..80),
            scale in prop::sample::select(vec![1i32, 7, 1 << 24, i32::MAX / 40]),
            dx in prop::sample::select(vec![0i32, 1000, -(1 << 30), (1 << 30) + 5]),
        ) {
            let p: Vec<Point> = v.iter().map(|&(x, y)| Point::new(x.saturating_mul(if scale > 7 { 1 } else { scale }).saturating_add(dx), y.saturating_mul(scale))).collect();
            let (mut s, mut a, mut b) = (Vec::new(), Vec::new(), Vec::new());
            convex_hull(&p, &mut s, &mut a);
            convex_hull_sorted(&p, &mut s, &mut b);
            prop_assert_eq!(a, b);
        }

        /// [`extent`] is the bounding box and the exact shoelace sum, on
        /// camera-sized coordinates (the `i64` sum) and on huge ones (the fallback).
        #[test]
        fn extent_is_the_box_and_the_exact_area(
            v in prop::collection::vec((-3000i32..3000, -3000i32..3000), 0..80),
            scale in prop::sample::select(vec![1i32, 300, 1 << 20]),
            dx in prop::sample::select(vec![0i32, 5000, -(1 << 30), i32::MAX / 2]),
        ) {
            let p: Vec<Point> = v.iter().map(|&(x, y)| Point::new(x.saturating_mul(scale).saturating_add(dx), y.saturating_mul(scale))).collect();
            let e = extent(&p);
            prop_assert_eq!(e.area2, signed_area2(&p));
            prop_assert_eq!(e.xmin, p.iter().map(|q| q.x).min().unwrap_or(i32::MAX));
            prop_assert_eq!(e.xmax, p.iter().map(|q| q.x).max().unwrap_or(i32::MIN));
            prop_assert_eq!(e.ymin, p.iter().map(|q| q.y).min().unwrap_or(i32::MAX));
            prop_assert_eq!(e.ymax, p.iter().map(|q| q.y).max().unwrap_or(i32::MIN));
        }

        /// The AVX2 build of [`extent`] is the generic one.
        #[test]
        fn extent_avx2_is_the_generic_one(
            v in prop::collection::vec((-3000i32..3000, -3000i32..3000), 0..300),
            dx in prop::sample::select(vec![0i32, -(1 << 30), i32::MAX / 2]),
        ) {
            let p: Vec<Point> = v.iter().map(|&(x, y)| Point::new(x.saturating_add(dx), y)).collect();
            let g = extent_generic(&p);
            prop_assert_eq!(extent(&p), g);
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU has AVX2.
                prop_assert_eq!(unsafe { extent_avx2(&p) }, g);
            }
        }

        /// Translation and 90° rotation leave area, perimeter and hull area unchanged.
        #[test]
        fn invariant_under_translation_and_rotation(
            v in prop::collection::vec((-50i32..50, -50i32..50), 3..40),
            dx in -1000i32..1000, dy in -1000i32..1000,
        ) {
            let p = pts(&v);
            let t: Vec<Point> = p.iter().map(|q| Point::new(q.x + dx, q.y + dy)).collect();
            let r: Vec<Point> = p.iter().map(|q| Point::new(-q.y, q.x)).collect();
            let (mut s, mut h0, mut h1, mut h2) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
            convex_hull(&p, &mut s, &mut h0);
            convex_hull(&t, &mut s, &mut h1);
            convex_hull(&r, &mut s, &mut h2);
            prop_assert_eq!(shoelace_area(&p), shoelace_area(&t));
            prop_assert_eq!(shoelace_area(&p), shoelace_area(&r));
            prop_assert!((perimeter(&h0) - perimeter(&h1)).abs() < 1e-9);
            prop_assert!((perimeter(&h0) - perimeter(&h2)).abs() < 1e-9);
            prop_assert_eq!(shoelace_area(&h0), shoelace_area(&h2));
        }
    }
}
