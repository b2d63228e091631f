//! `features_contour`: `FeatureExtractor::compute` on arbitrary point lists and an
//! arbitrary pixel size.
//!
//! Input: a mode byte (bit 0: pixel size from the next 8 bytes as an f64, else
//! 0.34 µm; bit 1: full-range i32 coordinates, else reduced modulo 4096 like a camera
//! frame), a u16 point count, that many (i32 x, i32 y) pairs, and the rest as
//! (i16, i16) pairs for a second contour.
//!
//! Checked: never panics; `Ok` or a `ContourError`; on `Ok` every feature is finite,
//! D in [0, 1), area_ratio ≥ 0, areas positive, and the hull strictly convex and
//! counter-clockwise. The second contour is computed on the reused extractor and on a
//! fresh one: scratch reuse must change nothing.
use super::{check_features, Bytes};
use guvsort::features::{ContourError, FeatureExtractor, Features};
use guvsort::geometry::Point;

fn check(r: &Result<Features, ContourError>, px: f64) {
    match r {
        Err(ContourError::BadPixelSize(p)) => assert_eq!(p.to_bits(), px.to_bits()),
        Err(e) => assert!(!e.to_string().is_empty()),
        Ok(f) => check_features(f, px),
    }
}

/// The whole check of one input.
pub fn run(data: &[u8]) {
    let mut u = Bytes(data);
    let mode = u.u8();
    let px = if mode & 1 == 1 { u.f64() } else { 0.34 };
    let wide = mode & 2 == 2;
    let n = u.u16() as usize;
    let mut pts = Vec::with_capacity(n.min(data.len()));
    for _ in 0..n {
        if u.is_empty() {
            break;
        }
        let (x, y) = (u.i32(), u.i32());
        pts.push(if wide {
            Point::new(x, y)
        } else {
            Point::new(x % 4096, y % 4096)
        });
    }
    let mut second = Vec::new();
    while !u.is_empty() {
        second.push(Point::new(u.i16() as i32, u.i16() as i32));
    }

    let mut fe = FeatureExtractor::new();
    let r = fe.compute(&pts, px);
    check(&r, px);
    if r.is_ok() {
        let h = fe.last_hull();
        assert!(h.len() >= 3);
        for i in 0..h.len() {
            let (o, a, b) = (h[i], h[(i + 1) % h.len()], h[(i + 2) % h.len()]);
            let cross = (a.x as i128 - o.x as i128) * (b.y as i128 - o.y as i128)
                - (a.y as i128 - o.y as i128) * (b.x as i128 - o.x as i128);
            assert!(
                cross > 0,
                "hull not strictly convex counter-clockwise at {i}: {h:?}"
            );
        }
    }
    let r2 = fe.compute(&second, px);
    check(&r2, px);
    let fresh = FeatureExtractor::new().compute(&second, px);
    assert_eq!(
        format!("{r2:?}"),
        format!("{fresh:?}"),
        "reused extractor differs"
    );
}
