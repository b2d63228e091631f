//! Plane geometry on integer pixel contours: shoelace area, convex hull, perimeter,
//! centroid.
//!
//! A contour is a closed polygon of pixel centres (`x` along the flow, `y` across), as
//! the acquisition software traces it (SCIENCE §1). Everything here is pure and
//! allocation-free: the convex hull writes into a caller-owned buffer, so the live
//! path can reuse one buffer for every event.
//!
//! Mask tracing (masks → contours) lives in [`crate::trace`].

/// One contour vertex: the centre of a boundary pixel, in pixel units.
///
/// `#[repr(C)]`: `x` then `y`, 8 bytes, so that a slice of points is a slice of `i32`
/// pairs (the hull's AVX2 column filter loads it so).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
#[repr(C)]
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

/// [`Extent`] of `poly`: the bounding box, and the shoelace sum taken in `i64` on
/// coordinates relative to the first vertex (the sum over a closed polygon does not
/// change under translation). With both spans below 2²⁰ and fewer than 2²¹ vertices
/// every relative coordinate is below 2²⁰, every term below 2⁴¹ and every partial sum
/// below 2⁶², so the sum is exact; otherwise the area is taken again with
/// [`signed_area2`] (any `i32` coordinates).
///
/// With AVX2 (`extent_avx2`) the box and the sum are one loop, four points at a
/// time: on a 1024-point contour 0.28 µs for both, against 0.14 µs for the box and
/// 0.56 µs for the sum as the compiler vectorised the two loops of `extent_generic`
/// for AVX2 (1.29 µs for [`signed_area2`] in the generic build; one process, best of
/// 15 or 9).
pub fn extent(poly: &[Point]) -> Extent {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2.
        return unsafe { extent_avx2(poly) };
    }
    extent_generic(poly)
}

/// [`extent`] with AVX2: the box and the sum of [`relative_area2`] in one loop over
/// the points, four at a time (eight `i32` per load). The box is the min and max of
/// the loaded values (even lanes x, odd lanes y); the sum takes, for points i…i+3 and
/// their successors (shifted by the first vertex, wrapping, as there), the `x·y'`
/// products of the even lanes and the `y·x'` ones of the odd lanes by sign-extended
/// 32×32→64-bit multiplies. The sums wrap in `i64`, so in any order they are the
/// scalar function's, bit for bit (`extent_avx2_is_the_generic_one`).
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn extent_avx2(poly: &[Point]) -> Extent {
    use std::arch::x86_64::*;
    let n = poly.len();
    if n < 5 {
        return extent_generic(poly);
    }
    let o = poly[0];
    let v = poly.as_ptr().cast::<i32>();
    // SAFETY: `Point` is two `i32` (`repr(C)`): `v` points at 2n values, and the loads
    // below read values 2i … 2i + 9 with i + 5 ≤ n.
    let at = |i: usize| unsafe { _mm256_loadu_si256(v.add(i).cast::<__m256i>()) };
    let org = _mm256_setr_epi32(o.x, o.y, o.x, o.y, o.x, o.y, o.x, o.y);
    let (mut acc, mut lo, mut hi) = (_mm256_setzero_si256(), at(0), at(0));
    let mut i = 0;
    while i + 5 <= n {
        let raw = at(2 * i);
        lo = _mm256_min_epi32(lo, raw);
        hi = _mm256_max_epi32(hi, raw);
        let a = _mm256_sub_epi32(raw, org);
        // The successors with x and y swapped: (y', x') in each pair.
        let b = _mm256_shuffle_epi32::<0b10_11_00_01>(_mm256_sub_epi32(at(2 * i + 2), org));
        let xy = _mm256_mul_epi32(a, b);
        let yx = _mm256_mul_epi32(_mm256_srli_epi64::<32>(a), _mm256_srli_epi64::<32>(b));
        acc = _mm256_add_epi64(acc, _mm256_sub_epi64(xy, yx));
        i += 4;
    }
    let (mut sums, mut los, mut his) = ([0i64; 4], [0i32; 8], [0i32; 8]);
    // SAFETY: 32 bytes into each 32-byte array.
    unsafe {
        _mm256_storeu_si256(sums.as_mut_ptr().cast::<__m256i>(), acc);
        _mm256_storeu_si256(los.as_mut_ptr().cast::<__m256i>(), lo);
        _mm256_storeu_si256(his.as_mut_ptr().cast::<__m256i>(), hi);
    }
    let pick = |l: &[i32; 8], odd: usize, f: fn(i32, i32) -> i32| {
        l.iter().skip(odd).step_by(2).copied().reduce(f).unwrap()
    };
    let (mut xmin, mut ymin) = (pick(&los, 0, i32::min), pick(&los, 1, i32::min));
    let (mut xmax, mut ymax) = (pick(&his, 0, i32::max), pick(&his, 1, i32::max));
    for p in &poly[i..] {
        (xmin, xmax) = (xmin.min(p.x), xmax.max(p.x));
        (ymin, ymax) = (ymin.min(p.y), ymax.max(p.y));
    }
    finish_extent(poly, (xmin, xmax, ymin, ymax), || {
        sums.iter()
            .fold(relative_chain(o, &poly[i..]), |s, &l| s.wrapping_add(l))
    })
}

#[inline(always)]
fn extent_generic(poly: &[Point]) -> Extent {
    let (mut xmin, mut xmax, mut ymin, mut ymax) = (i32::MAX, i32::MIN, i32::MAX, i32::MIN);
    for p in poly {
        xmin = xmin.min(p.x);
        xmax = xmax.max(p.x);
        ymin = ymin.min(p.y);
        ymax = ymax.max(p.y);
    }
    finish_extent(poly, (xmin, xmax, ymin, ymax), || relative_area2(poly))
}

/// [`Extent`] from `poly`'s box: the shoelace sum from `small_area2` where it is exact
/// (both spans below 2²⁰, fewer than 2²¹ vertices), else [`signed_area2`].
#[inline(always)]
fn finish_extent(
    poly: &[Point],
    (xmin, xmax, ymin, ymax): (i32, i32, i32, i32),
    small_area2: impl FnOnce() -> i64,
) -> Extent {
    let mut e = Extent {
        xmin,
        xmax,
        ymin,
        ymax,
        area2: 0,
    };
    if poly.len() >= 3 {
        e.area2 = if e.small_spans() && poly.len() < EXTENT_MAX_POINTS {
            small_area2() as i128
        } else {
            signed_area2(poly)
        };
    }
    e
}

impl Extent {
    /// Both spans below 2²⁰: coordinates relative to any point inside are below 2²⁰,
    /// and their shoelace terms below 2⁴¹ ([`extent`], [`hull_metrics`]).
    fn small_spans(&self) -> bool {
        (self.xmax as i64 - self.xmin as i64) < EXTENT_SMALL_SPAN
            && (self.ymax as i64 - self.ymin as i64) < EXTENT_SMALL_SPAN
    }
}

/// The shoelace sum of `poly` (at least one vertex) on coordinates relative to its first
/// vertex, in wrapping `i64` arithmetic: exact under the bounds of [`extent`]. The
/// closing edge's term is 0 there (its end is the origin).
#[inline(always)]
fn relative_area2(poly: &[Point]) -> i64 {
    relative_chain(poly[0], poly)
}

/// The shoelace terms of the open chain `pts` (consecutive pairs) relative to `o`,
/// summed wrapping in `i64`.
#[inline(always)]
fn relative_chain(o: Point, pts: &[Point]) -> i64 {
    let rel = |p: Point| (p.x.wrapping_sub(o.x) as i64, p.y.wrapping_sub(o.y) as i64);
    pts.windows(2).fold(0i64, |s, w| {
        let ((ax, ay), (bx, by)) = (rel(w[0]), rel(w[1]));
        s.wrapping_add(ax.wrapping_mul(by).wrapping_sub(bx.wrapping_mul(ay)))
    })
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

/// Area (px²), perimeter (px) and area centroid (px; `None` for zero area) of a convex
/// polygon: [`shoelace_area`] to the bit, [`perimeter`] and [`centroid`] to rounding.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HullMetrics {
    pub area: f64,
    pub perimeter: f64,
    pub centroid: Option<(f64, f64)>,
}

/// Hull vertices up to which [`hull_metrics`] takes its four-lane sums (each lane's
/// integer area sum, at most `HULL_LANES_MAX / 4` terms below 2⁴¹, stays exact in
/// `f64`).
const HULL_LANES_MAX: usize = 1 << 14;

/// [`HullMetrics`] of the convex polygon `hull` of points within `ext` (the bounding
/// box of the points it is the hull of, from [`extent`]).
///
/// One pass over the edges instead of three when `ext` spans less than 2²⁰ in x and
/// y (every camera contour) and the hull has at most 2¹⁴ (`HULL_LANES_MAX`) vertices:
/// coordinates relative to the first vertex are below 2²⁰, so the shoelace terms
/// (below 2⁴¹), the edges' squared lengths and the coordinate sums are exact in
/// `f64`. The edges are summed in four lanes — edge j (from vertex j − 1 to j, the
/// closing edge last) in lane (j − 1) mod 4, the lanes added as (0 + 1) + (2 + 3) — so
/// that with AVX2 four edges are one step (`hull_metrics_avx2`: on the 101-vertex
/// hull of a 1024-point ellipse 0.15 µs against 0.37 µs for the one-lane loop before,
/// most of it the one square root per edge; 24 vertices 0.06–0.09 µs against 0.09).
/// The generic build sums in the same order, so both give the same bits on every CPU
/// (`hull_metrics_avx2_is_the_generic_one`). The area is the exact integer sum; the
/// perimeter and the centroid differ from [`perimeter`] and [`centroid`] (one lane,
/// other order) by rounding only. Other extents take the three functions.
pub fn hull_metrics(hull: &[Point], ext: &Extent) -> HullMetrics {
    let n = hull.len();
    if !ext.small_spans() || !(3..=HULL_LANES_MAX).contains(&n) {
        return HullMetrics {
            area: shoelace_area(hull),
            perimeter: perimeter(hull),
            centroid: centroid(hull),
        };
    }
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2; 3 ≤ n ≤ HULL_LANES_MAX and small spans (checked).
        return unsafe { hull_metrics_avx2(hull) };
    }
    hull_metrics_generic(hull)
}

/// The four lanes' perimeter, x-moment and y-moment sums (`per`, `cx`, `cy`) and the
/// exact twice-area `a2` of a hull, finished into [`HullMetrics`] (`o`: the first
/// vertex, which the coordinates are relative to).
fn finish_hull_metrics(
    o: Point,
    a2: i64,
    per: [f64; 4],
    cx: [f64; 4],
    cy: [f64; 4],
) -> HullMetrics {
    let sum = |a: [f64; 4]| (a[0] + a[1]) + (a[2] + a[3]);
    let (cx, cy, a2f) = (sum(cx), sum(cy), a2 as f64);
    HullMetrics {
        area: a2.unsigned_abs() as f64 * 0.5,
        perimeter: sum(per),
        centroid: (a2 != 0).then(|| (cx / (3.0 * a2f) + o.x as f64, cy / (3.0 * a2f) + o.y as f64)),
    }
}

/// Adds edge `(x0, y0) → (x1, y1)` (relative to the first vertex) to lane `l` of the
/// sums of [`hull_metrics`]; returns its shoelace term.
#[inline(always)]
fn hull_edge(
    (x0, y0): (i64, i64),
    (x1, y1): (i64, i64),
    l: usize,
    sums: (&mut [f64; 4], &mut [f64; 4], &mut [f64; 4]),
) -> i64 {
    let c = x0 * y1 - x1 * y0;
    let (dx, dy) = ((x1 - x0) as f64, (y1 - y0) as f64);
    sums.0[l] += (dx * dx + dy * dy).sqrt();
    let cf = c as f64;
    sums.1[l] += (x0 as f64 + x1 as f64) * cf;
    sums.2[l] += (y0 as f64 + y1 as f64) * cf;
    c
}

/// [`hull_metrics`]' four-lane sums, one edge at a time (3 ≤ n, small spans).
fn hull_metrics_generic(hull: &[Point]) -> HullMetrics {
    let o = hull[0];
    // Within the extent: the differences fit i32 and are exact as i64.
    let d = |q: Point| ((q.x - o.x) as i64, (q.y - o.y) as i64);
    let (mut per, mut cx, mut cy) = ([0.0f64; 4], [0.0f64; 4], [0.0f64; 4]);
    let (mut a2, mut prev) = (0i64, (0i64, 0i64));
    let mut chunks = hull[1..].chunks_exact(4);
    for ch in &mut chunks {
        for (l, &p) in ch.iter().enumerate() {
            let q = d(p);
            a2 += hull_edge(prev, q, l, (&mut per, &mut cx, &mut cy));
            prev = q;
        }
    }
    // The rest, and the closing edge back to the first vertex.
    for (l, &p) in chunks.remainder().iter().chain([&o]).enumerate() {
        let q = d(p);
        a2 += hull_edge(prev, q, l, (&mut per, &mut cx, &mut cy));
        prev = q;
    }
    finish_hull_metrics(o, a2, per, cx, cy)
}

/// [`hull_metrics_generic`] with four edges per step: vertices j − 1 … j + 2 and
/// j … j + 3 loaded as `i32` pairs, made relative to the first vertex, split into x
/// and y and widened to `f64` (exact), then the same operations lane by lane (no
/// fused multiply-add, as there). The area's terms are summed in `f64` too: each lane
/// adds at most `HULL_LANES_MAX / 4` = 2¹² terms below 2⁴¹, so every partial sum is
/// an integer below 2⁵³, exact, and the lanes' sum converted back is the `i64` sum.
///
/// # Safety
/// The CPU must support AVX2; `3 ≤ hull.len() ≤ HULL_LANES_MAX`, and the hull's
/// spans below 2²⁰.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn hull_metrics_avx2(hull: &[Point]) -> HullMetrics {
    use std::arch::x86_64::*;
    let n = hull.len();
    let o = hull[0];
    let v = hull.as_ptr().cast::<i32>();
    let org = _mm256_setr_epi32(o.x, o.y, o.x, o.y, o.x, o.y, o.x, o.y);
    // x of the four points to the low half, y to the high half.
    let split = _mm256_setr_epi32(0, 2, 4, 6, 1, 3, 5, 7);
    // SAFETY: `Point` is two `i32` (`repr(C)`): vertices i … i + 3 are values 2i …
    // 2i + 7, and the loop below loads from i ≤ n − 4.
    let load = |i: usize| {
        let r = _mm256_sub_epi32(unsafe { _mm256_loadu_si256(v.add(2 * i).cast()) }, org);
        let r = _mm256_permutevar8x32_epi32(r, split);
        (
            _mm256_cvtepi32_pd(_mm256_castsi256_si128(r)),
            _mm256_cvtepi32_pd(_mm256_extracti128_si256::<1>(r)),
        )
    };
    let zero = _mm256_setzero_pd();
    let (mut per, mut cx, mut cy, mut a2) = (zero, zero, zero, zero);
    let mut j = 1;
    while j + 4 <= n {
        let ((x0, y0), (x1, y1)) = (load(j - 1), load(j));
        let c = _mm256_sub_pd(_mm256_mul_pd(x0, y1), _mm256_mul_pd(x1, y0));
        a2 = _mm256_add_pd(a2, c);
        let (dx, dy) = (_mm256_sub_pd(x1, x0), _mm256_sub_pd(y1, y0));
        let len2 = _mm256_add_pd(_mm256_mul_pd(dx, dx), _mm256_mul_pd(dy, dy));
        per = _mm256_add_pd(per, _mm256_sqrt_pd(len2));
        cx = _mm256_add_pd(cx, _mm256_mul_pd(_mm256_add_pd(x0, x1), c));
        cy = _mm256_add_pd(cy, _mm256_mul_pd(_mm256_add_pd(y0, y1), c));
        j += 4;
    }
    let lanes = |r: __m256d| {
        let mut a = [0.0f64; 4];
        // SAFETY: 32 bytes into a 32-byte array.
        unsafe { _mm256_storeu_pd(a.as_mut_ptr(), r) };
        a
    };
    let (mut per, mut cx, mut cy) = (lanes(per), lanes(cx), lanes(cy));
    let mut a2 = lanes(a2).iter().map(|&s| s as i64).sum::<i64>();
    let d = |q: Point| ((q.x - o.x) as i64, (q.y - o.y) as i64);
    let mut prev = d(hull[j - 1]);
    // The rest, and the closing edge back to the first vertex, as the generic build.
    for (l, &p) in hull[j..].iter().chain([&o]).enumerate() {
        let q = d(p);
        a2 += hull_edge(prev, q, l, (&mut per, &mut cx, &mut cy));
        prev = q;
    }
    finish_hull_metrics(o, a2, per, cx, cy)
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
/// or beyond a chord of the same chain's points up to four columns to either side is
/// dropped before the chain's turn tests, eight points at a time with AVX2
/// (`filtered_chain`; the hull of a 1024-point ellipse 1.8× faster than with the
/// neighbour columns' chord, tested one column at a time, 100 points 1.3×).
/// Consecutive points of one column update it once. Coordinates beyond the filter's
/// ±2²⁸ in y take the chain with the neighbour test only. A point set spread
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
    if ext.ymin > -FILTER_Y
        && ext.ymax < FILTER_Y
        && lo > -SMALL_COORD
        && hi < SMALL_COORD
        && 2 * (PAD + span as usize) <= MASK_WORDS * 64
    {
        // Columns as (lowest y, −highest y): both kept by `min`, and both chains' turn
        // filters one comparison ([`filtered_chain`]).
        let span = span as usize;
        scratch.resize(padded_columns(span), Point::new(EMPTY, EMPTY));
        fill_columns(points, xmin, &mut scratch[PAD..PAD + span], |c, y0, y1| {
            c.x = c.x.min(y0);
            c.y = c.y.min(-y1);
        });
        filtered_chain(scratch, span, xmin, hull);
    } else {
        scratch.resize(span as usize, Point::new(i32::MAX, i32::MIN));
        fill_columns(points, xmin, scratch, |c, y0, y1| {
            c.x = c.x.min(y0);
            c.y = c.y.max(y1);
        });
        if lo > -SMALL_COORD && hi < SMALL_COORD {
            column_chain(scratch, xmin, hull, |o, a, b| cross_small(o, a, b) <= 0);
        } else {
            column_chain(scratch, xmin, hull, |o, a, b| cross(o, a, b) <= 0);
        }
    }
    if hull.len() < 3 {
        convex_hull_sorted(points, scratch, hull);
    }
}

/// Updates column `x − xmin` of `cols` with the lowest and highest y of each run of
/// consecutive points in one column. A traced contour's steep parts are such runs:
/// merged in registers, their column is updated once (updating it per point made each
/// point wait for the previous one's store).
#[inline(always)]
fn fill_columns(
    points: &[Point],
    xmin: i32,
    cols: &mut [Point],
    update: impl Fn(&mut Point, i32, i32),
) {
    let mut col =
        |x: i32, y0: i32, y1: i32| update(&mut cols[(x as i64 - xmin as i64) as usize], y0, y1);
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
}

/// Chords to 1…`CHORDS` columns on each side that [`filtered_chain`] tests a column's
/// point against. At 4 the points left for the chain are close to the hull's vertices
/// (a 1024-point ellipse: 118 of 720, hull 101; chords to 1 column only left 233).
const CHORDS: usize = 4;

/// The filtered chain's y range, ±2²⁸ (camera contours are within a few thousand
/// pixels). Its filter adds two values and doubles one in `i32`; within this range and
/// with [`EMPTY`] for an empty column that never overflows, and a chord with an empty
/// end never drops a point (`EMPTY + v > 2·w` for any values v, w in range).
const FILTER_Y: i32 = 1 << 28;

/// An empty column's lowest y and −highest y in the filtered chain: above every value
/// in range, so that its point is dropped by every chord (`2·EMPTY ≥` any sum).
const EMPTY: i32 = (1 << 30) - 1;

/// Words of the filter's bit mask (two points per column, 64 per word): spans up to
/// `MASK_WORDS · 32` columns take [`filtered_chain`].
const MASK_WORDS: usize = 128;

/// Empty columns on either side of the filtered chain's columns, so that every chord
/// of every column exists (one with an empty end drops nothing, as a missing one).
const PAD: usize = CHORDS;

/// Columns of the filtered chain for `span` columns of points: [`PAD`] before them,
/// and after them enough that the filter's eight-wide loads of the last points stay
/// inside.
fn padded_columns(span: usize) -> usize {
    (2 * (PAD + span)).next_multiple_of(8) / 2 + PAD
}

/// The monotone chain over columns of `(lowest y, −highest y)` (y within ±[`FILTER_Y`],
/// x within ±2³⁰, empty columns [`EMPTY`]; the points' columns start at `cols[PAD]`,
/// `span` of them, with [`padded_columns`] in all), after a filter that drops every
/// column point lying on or beyond the chord between the same chain's points
/// 1…[`CHORDS`] columns to either side, and every empty column's. Such a point is not
/// a vertex of the hull (it is a convex combination of the chord's ends, or collinear
/// with them), and removing non-vertices leaves the hull of the rest unchanged, so the
/// chain gives the hull [`column_chain`] gives (`filtered_hull_equals_sorted_hull`). A
/// chord with an empty end drops nothing; the first and last columns are never empty.
/// Storing −highest y makes the upper chain's test the lower one's
/// (`2·v ≥ v₋ₖ + v₊ₖ`), so the filter is one loop over the columns as `i32` pairs,
/// eight at a time with AVX2 ([`keep_masks`]), and the chain runs its branchy turn
/// tests only on the few points left (a 1024-point ellipse: 118 of 720, hull 101;
/// chords to one column only left 233).
fn filtered_chain(cols: &[Point], span: usize, xmin: i32, hull: &mut Vec<Point>) {
    let end = 2 * (PAD + span);
    let words = end.div_ceil(64);
    let mut masks = [0u64; MASK_WORDS];
    let masks = &mut masks[..words];
    keep_masks(cols, end, masks);
    const LOWER: u64 = 0x5555_5555_5555_5555;
    let (first, last) = (PAD, PAD + span - 1);
    // xmin + (c − PAD) ≤ xmax: no overflow.
    let at = |c: usize, y: i32| Point::new(xmin + (c - PAD) as i32, y);
    let push = |hull: &mut Vec<Point>, floor: usize, p: Point| {
        while hull.len() >= floor && cross_small(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0
        {
            hull.pop();
        }
        hull.push(p);
    };
    // The lower chain, left to right (bit 2c: column c's lowest point).
    for (w, &word) in masks.iter().enumerate() {
        let mut m = word & LOWER;
        while m != 0 {
            let c = (w * 64 + m.trailing_zeros() as usize) / 2;
            m &= m - 1;
            push(hull, 2, at(c, cols[c].x));
        }
    }
    let high = |c: usize| -cols[c].y;
    if high(last) != cols[last].x {
        push(hull, 2, at(last, high(last)));
    }
    // The upper chain, right to left (bit 2c + 1), without the last column (done) and
    // the first column's highest point when it is its lowest.
    let floor = hull.len() + 1;
    for (w, &word) in masks.iter().enumerate().rev() {
        let mut m = word & !LOWER;
        while m != 0 {
            let b = 63 - m.leading_zeros() as usize;
            m &= !(1u64 << b);
            let c = (w * 64 + b) / 2;
            if c != last && (c > first || high(first) != cols[first].x) {
                push(hull, floor, at(c, high(c)));
            }
        }
    }
    push(hull, floor, at(first, cols[first].x));
    hull.pop(); // the first point is repeated at the end
}

/// Whether value `j` of the columns as `i32` pairs (`2c`: column c's lowest y,
/// `2c + 1`: its −highest y; `PAD ≤ c < cols.len() − PAD`) is strictly below every
/// chord of its chain's values 1…[`CHORDS`] columns to either side. In `i32`, as the
/// AVX2 build (no overflow for the values [`filtered_chain`] takes).
#[inline(always)]
fn keep_point(cols: &[Point], j: usize) -> bool {
    let v = |j: usize| {
        let p = cols[j / 2];
        if j.is_multiple_of(2) {
            p.x
        } else {
            p.y
        }
    };
    let m2 = v(j).wrapping_mul(2);
    (1..=CHORDS).all(|k| v(j - 2 * k).wrapping_add(v(j + 2 * k)) > m2)
}

/// [`keep_point`] of values `2·PAD .. end`, as bits (`j` at bit `j % 64` of word
/// `j / 64`; the others 0).
fn keep_masks(cols: &[Point], end: usize, masks: &mut [u64]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2.
        return unsafe { keep_masks_avx2(cols, end, masks) };
    }
    keep_masks_generic(cols, end, masks);
}

fn keep_masks_generic(cols: &[Point], end: usize, masks: &mut [u64]) {
    masks.fill(0);
    for j in 2 * PAD..end {
        masks[j / 64] |= u64::from(keep_point(cols, j)) << (j % 64);
    }
}

/// [`keep_masks`], eight values at a time.
///
/// # Safety
/// The CPU must support AVX2.
///
/// # Panics
/// If `cols` is shorter than [`padded_columns`] for `end / 2 − PAD` columns.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn keep_masks_avx2(cols: &[Point], end: usize, masks: &mut [u64]) {
    use std::arch::x86_64::*;
    masks.fill(0);
    let stop = end.next_multiple_of(8);
    assert!(end >= 2 * PAD && 2 * cols.len() >= stop + 2 * CHORDS);
    let v = cols.as_ptr().cast::<i32>();
    // SAFETY: `Point` is two `i32` (`repr(C)`), so `v` points at 2·cols.len() values,
    // and the loads below reach from j − 2·CHORDS ≥ 0 to j + 7 + 2·CHORDS < stop +
    // 2·CHORDS (asserted).
    let at = |i: usize| unsafe { _mm256_loadu_si256(v.add(i).cast::<__m256i>()) };
    // From 2·PAD, a multiple of 8: the eight bits of a step never straddle two words.
    let mut j = 2 * PAD;
    while j < stop {
        let m = at(j);
        let m2 = _mm256_add_epi32(m, m);
        let mut keep = _mm256_set1_epi32(-1);
        for k in 1..=CHORDS {
            let s = _mm256_add_epi32(at(j - 2 * k), at(j + 2 * k));
            keep = _mm256_and_si256(keep, _mm256_cmpgt_epi32(s, m2));
        }
        let bits = _mm256_movemask_ps(_mm256_castsi256_ps(keep)) as u32;
        masks[j / 64] |= u64::from(bits) << (j % 64);
        j += 8;
    }
    // Values from `end` on are padding, empty: their bits are 0 already.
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

    /// Long hulls (of the bench's ellipses, 64 to 4096 points) take the AVX2 loop many
    /// times: the same bits as the generic sums, and the one-lane functions' values to
    /// rounding.
    #[test]
    fn hull_metrics_of_long_hulls() {
        let (mut s, mut h) = (Vec::new(), Vec::new());
        for n in [64, 100, 255, 1024, 4096] {
            let p = crate::simulate::ellipse_contour(n);
            let e = extent(&p);
            convex_hull_in(&p, &e, &mut s, &mut h);
            let (m, g) = (hull_metrics(&h, &e), hull_metrics_generic(&h));
            assert_eq!(m, g, "{n}");
            assert_eq!(m.area, shoelace_area(&h));
            assert!((m.perimeter / perimeter(&h) - 1.0).abs() < 1e-14, "{n}");
            let ((x, y), (u, w)) = (m.centroid.unwrap(), centroid(&h).unwrap());
            assert!((x - u).abs() < 1e-10 && (y - w).abs() < 1e-10, "{n}");
        }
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

        /// Spans of 1–200 columns, every column filled (as in a traced contour) or some
        /// left empty (a sampled curve): the filtered chain's hull is the sorted one,
        /// also with y scaled to the filter's ±2²⁸ bound and x shifted to ±2³⁰.
        #[test]
        fn filtered_hull_equals_sorted_hull(
            span in 1i32..200,
            extra in prop::collection::vec((0i32..200, -60i32..60), 0..300),
            per_column in prop::collection::vec((-60i32..60, prop::bool::weighted(0.8)), 200),
            scale in prop::sample::select(vec![1i32, 3, 1 << 10, (FILTER_Y - 1) / 60]),
            dx in prop::sample::select(vec![0i32, 1000, -(1 << 30) + 300, (1 << 30) - 300]),
            gaps in prop::bool::ANY,
        ) {
            let mut p: Vec<Point> = (0..span)
                .filter(|&c| !gaps || c == 0 || c == span - 1 || per_column[c as usize].1)
                .map(|c| Point::new(c, per_column[c as usize].0))
                .collect();
            p.extend(extra.iter().take(if gaps { 20 } else { 300 }).map(|&(x, y)| Point::new(x % span, y)));
            for q in &mut p {
                (q.x, q.y) = (q.x + dx, q.y * scale);
            }
            let (mut s, mut a, mut b) = (Vec::new(), Vec::new(), Vec::new());
            convex_hull(&p, &mut s, &mut a);
            convex_hull_sorted(&p, &mut s, &mut b);
            prop_assert_eq!(a, b);
        }

        /// The AVX2 filter keeps exactly the points the scalar one keeps.
        #[test]
        fn keep_masks_avx2_are_the_generic_ones(
            cols in prop::collection::vec((-FILTER_Y + 1..FILTER_Y, -FILTER_Y + 1..FILTER_Y, 0u8..8), 1..300),
            small in prop::bool::ANY,
        ) {
            // Some columns empty (1 in 8), values near the range's ends or small ones.
            let span = cols.len();
            let mut padded = vec![Point::new(EMPTY, EMPTY); padded_columns(span)];
            for (c, &(a, b, e)) in cols.iter().enumerate() {
                padded[PAD + c] = match (e, small) {
                    (0, _) => Point::new(EMPTY, EMPTY),
                    (_, true) => Point::new(a % 7, b % 7),
                    _ => Point::new(a, b),
                };
            }
            let end = 2 * (PAD + span);
            let words = end.div_ceil(64);
            let mut g = vec![0u64; words];
            keep_masks_generic(&padded, end, &mut g);
            let mut d = vec![0u64; words];
            keep_masks(&padded, end, &mut d);
            prop_assert_eq!(&d, &g);
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx2") {
                let mut v = vec![0u64; words];
                unsafe { keep_masks_avx2(&padded, end, &mut v) };
                prop_assert_eq!(&v, &g);
            }
            // Empty columns and the padding keep nothing.
            for j in 0..end {
                if padded[j / 2].x == EMPTY {
                    prop_assert_eq!(g[j / 64] >> (j % 64) & 1, 0);
                }
            }
        }

        /// One loop gives the three functions' bits: hulls of small and far-shifted
        /// point sets, and of spans beyond 2²⁰ (the three functions themselves).
        #[test]
        fn hull_metrics_are_the_three_functions(
            v in prop::collection::vec((-3000i32..3000, -3000i32..3000), 0..200),
            scale in prop::sample::select(vec![1i32, 17, 1 << 9, 1 << 18]),
            dx in prop::sample::select(vec![0i32, 5000, -(1 << 30), i32::MAX / 2]),
        ) {
            let p: Vec<Point> = v.iter().map(|&(x, y)| Point::new(x.saturating_mul(scale).saturating_add(dx), y.saturating_mul(scale))).collect();
            let (mut s, mut h) = (Vec::new(), Vec::new());
            let e = extent(&p);
            convex_hull_in(&p, &e, &mut s, &mut h);
            let m = hull_metrics(&h, &e);
            prop_assert_eq!(m.area.to_bits(), shoelace_area(&h).to_bits());
            // Four lanes against one: the same sums in another order, each within the
            // rounding bound of a sum of n terms, 2n·ε·Σ|term|.
            let n = h.len() as f64;
            let bound = |abs_sum: f64| 2.0 * n * f64::EPSILON * abs_sum;
            prop_assert!((m.perimeter - perimeter(&h)).abs() <= bound(m.perimeter), "{} {}", m.perimeter, perimeter(&h));
            match (m.centroid, centroid(&h)) {
                (Some((x, y)), Some((u, w))) => {
                    // Σ|(x₀ + x₁)·c| over the edges, relative to the first vertex, over 3·2A.
                    let o = h[0];
                    let (mut sx, mut sy) = (0.0f64, 0.0f64);
                    for (a, b) in h.iter().zip(h.iter().cycle().skip(1)) {
                        let (x0, y0) = ((a.x - o.x) as f64, (a.y - o.y) as f64);
                        let (x1, y1) = ((b.x - o.x) as f64, (b.y - o.y) as f64);
                        let c = (x0 * y1 - x1 * y0).abs();
                        sx += (x0 + x1).abs() * c;
                        sy += (y0 + y1).abs() * c;
                    }
                    let a6 = 6.0 * m.area;
                    let tol = |s: f64, at: f64| bound(s) / a6 + 4.0 * f64::EPSILON * at.abs();
                    prop_assert!((x - u).abs() <= tol(sx, u) && (y - w).abs() <= tol(sy, w), "{x} {y} against {u} {w}");
                }
                (a, b) => prop_assert_eq!(a, b),
            }
        }

        /// The AVX2 build of [`hull_metrics`] is the generic one, bit for bit (the
        /// features, and so the decisions, do not depend on the CPU): hulls of 3 to
        /// ~200 vertices, every remainder of four, small and far-shifted coordinates.
        #[test]
        fn hull_metrics_avx2_is_the_generic_one(
            v in prop::collection::vec((-3000i32..3000, -3000i32..3000), 3..400),
            // Spans up to 2·3000·170 < 2²⁰: the four-lane sums (checked below).
            scale in prop::sample::select(vec![1i32, 17, 170]),
            dx in prop::sample::select(vec![0i32, 5000, -(1 << 30), i32::MAX / 2]),
        ) {
            let p: Vec<Point> = v.iter().map(|&(x, y)| Point::new(x.saturating_mul(scale).saturating_add(dx), y.saturating_mul(scale))).collect();
            let (mut s, mut h) = (Vec::new(), Vec::new());
            let e = extent(&p);
            convex_hull_in(&p, &e, &mut s, &mut h);
            prop_assume!(h.len() >= 3 && e.small_spans());
            let g = hull_metrics_generic(&h);
            let bits = |m: HullMetrics| (m.area.to_bits(), m.perimeter.to_bits(), m.centroid.map(|(x, y)| (x.to_bits(), y.to_bits())));
            prop_assert_eq!(bits(hull_metrics(&h, &e)), bits(g));
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU has AVX2; the length and spans are checked above.
                prop_assert_eq!(bits(unsafe { hull_metrics_avx2(&h) }), bits(g));
            }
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
            scale in prop::sample::select(vec![1i32, 349, 1 << 20]),
        ) {
            // Spans up to ±2³¹ (scaled y): the vector sum wraps and the i128 one is taken.
            let p: Vec<Point> = v.iter().map(|&(x, y)| Point::new(x.saturating_add(dx), y.saturating_mul(scale))).collect();
            let g = extent_generic(&p);
            prop_assert_eq!(g.area2, signed_area2(&p));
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
