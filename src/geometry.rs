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
    let (mut a2, mut cx, mut cy) = (0.0f64, 0.0f64, 0.0f64);
    let mut prev = poly[n - 1];
    for &p in poly {
        let d = |q: Point| ((q.x as i64 - o.x as i64) as f64, (q.y as i64 - o.y as i64) as f64);
        let ((x0, y0), (x1, y1)) = (d(prev), d(p));
        let c = x0 * y1 - x1 * y0;
        a2 += c;
        cx += (x0 + x1) * c;
        cy += (y0 + y1) * c;
        prev = p;
    }
    if a2 == 0.0 {
        return None;
    }
    Some((cx / (3.0 * a2) + o.x as f64, cy / (3.0 * a2) + o.y as f64))
}

/// Exact for any `i32` points: differences (< 2³²) in i64, products (< 2⁶⁴) in i128.
fn cross(o: Point, a: Point, b: Point) -> i128 {
    let d = |p: Point, q: Point| ((p.x as i64 - q.x as i64) as i128, (p.y as i64 - q.y as i64) as i128);
    let ((ax, ay), (bx, by)) = (d(a, o), d(b, o));
    ax * by - ay * bx
}

/// Convex hull of `points` (Andrew's monotone chain), written counter-clockwise into
/// `hull` without repeated or collinear vertices.
///
/// `scratch` receives a sorted, de-duplicated copy of the points; both buffers are
/// cleared first and only grow when a contour is longer than any before, so a caller
/// that keeps them does not allocate per event. Fewer than three distinct or all
/// collinear points give a hull of fewer than three vertices (zero area).
pub fn convex_hull(points: &[Point], scratch: &mut Vec<Point>, hull: &mut Vec<Point>) {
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
        let p = pts(&[(0, 0), (2, 0), (4, 0), (4, 4), (2, 2), (0, 4), (0, 4), (1, 1)]);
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
