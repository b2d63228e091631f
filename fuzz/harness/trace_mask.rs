//! `trace_mask`: `Tracer::trace` on an arbitrary mask of arbitrary size (≤ 256 × 256), then
//! `FeatureExtractor::compute` on the traced contour.
//!
//! Checked: the call returns (never panics); on `Ok` the contour is non-empty, every
//! point is a foreground pixel inside the frame, consecutive points (including last →
//! first) are 8-connected and distinct unless the contour is a single pixel, the first
//! point is `info.start` and is the raster-first pixel of the traced blob, and
//! `info.len` is the contour length; `Empty` only for an all-zero mask. Features are
//! `Ok` or a `ContourError`, and on `Ok` finite with D in [0, 1).
use super::{check_features, Bytes};
use guvsort::features::FeatureExtractor;
use guvsort::geometry::Point;
use guvsort::trace::{TraceError, Tracer};

/// The whole check of one input: width − 1, height − 1, mode, then mask bytes.
pub fn run(data: &[u8]) {
    let mut u = Bytes(data);
    let (w, h, mode) = (u.u8() as usize + 1, u.u8() as usize + 1, u.u8());
    let n = w * h;
    let rest = u.rest();
    // Dense masks from bits (mode odd: 1 bit per pixel, so small inputs fill whole
    // frames) or from bytes (nonzero = inside, any value).
    let mask: Vec<u8> = if mode & 1 == 1 {
        (0..n)
            .map(|i| rest.get(i / 8).map_or(0, |b| (b >> (i % 8)) & 1) * 255)
            .collect()
    } else {
        (0..n).map(|i| rest.get(i).copied().unwrap_or(0)).collect()
    };
    let mut t = Tracer::new();
    let mut out = vec![Point::new(-7, -7)]; // must be cleared
                                            // A wrong buffer size is an error, not a panic.
    if mode & 2 == 2 {
        let e = t.trace(&mask[..n - 1], w, h, &mut out).unwrap_err();
        assert!(matches!(e, TraceError::BufferSize { .. }), "{e:?}");
        assert!(out.is_empty());
    }
    let inside = |p: &Point| {
        p.x >= 0
            && p.y >= 0
            && (p.x as usize) < w
            && (p.y as usize) < h
            && mask[p.y as usize * w + p.x as usize] != 0
    };
    match t.trace(&mask, w, h, &mut out) {
        Err(TraceError::Empty) => {
            assert!(mask.iter().all(|&v| v == 0), "Empty for a mask with pixels");
            assert!(out.is_empty());
        }
        Err(e) => panic!("unexpected error {e:?} for a {w}×{h} mask"),
        Ok(info) => {
            assert!(!out.is_empty());
            assert_eq!(info.len, out.len());
            assert_eq!(out[0], info.start);
            assert!(info.blob_pixels >= 1 && info.blob_pixels <= n);
            for p in &out {
                assert!(inside(p), "{p:?} is not a mask pixel");
            }
            let k = out.len();
            for i in 0..k {
                let (a, b) = (out[i], out[(i + 1) % k]);
                assert!(
                    (a.x - b.x).abs() <= 1 && (a.y - b.y).abs() <= 1,
                    "{a:?} -> {b:?} not 8-connected"
                );
                if k > 1 {
                    assert_ne!(a, b, "repeated vertex at {i}");
                }
            }
            // No foreground pixel of the frame comes before the start in raster order
            // within the start's row to its left, unless it belongs to another blob;
            // the start is at least the first pixel of its own blob: nothing above it
            // touches it.
            let s = info.start;
            for (dx, dy) in [(-1, 0), (-1, -1), (0, -1), (1, -1)] {
                let q = Point::new(s.x + dx, s.y + dy);
                assert!(
                    !inside(&q),
                    "start {s:?} has a foreground neighbour {q:?} before it"
                );
            }
            // The tracer is reusable: a second trace of the same mask gives the same.
            let mut again = Vec::new();
            assert_eq!(t.trace(&mask, w, h, &mut again), Ok(info));
            assert_eq!(again, out);

            let px = [0.34, 1.0, 1e-3, 7.5][(mode >> 2) as usize & 3];
            match FeatureExtractor::new().compute(&out, px) {
                Err(_) => {}
                Ok(f) => {
                    check_features(&f, px);
                    // A traced contour lies in the frame.
                    assert!(
                        f.size_x <= w as f64 * px * (1.0 + 1e-12)
                            && f.size_y <= h as f64 * px * (1.0 + 1e-12)
                    );
                }
            }
        }
    }
}
