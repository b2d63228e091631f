//! Per-event shape features in the Shape-In / dclab convention (SCIENCE §2).
//!
//! | feature      | definition                                                     | unit |
//! |--------------|----------------------------------------------------------------|------|
//! | `area_msd`   | shoelace area of the raw contour                               | px²  |
//! | `area_cvx`   | shoelace area of the convex hull of the contour points         | px²  |
//! | `area_um`    | `area_cvx · px²` — the area *A* of the paper                   | µm²  |
//! | `deform`     | `1 − 2·sqrt(π·area_cvx)/P_hull` (hull area and hull perimeter) | 1    |
//! | `area_ratio` | `area_cvx / area_msd` ("porosity", ≥ 1)                        | 1    |
//! | `pos_x`      | hull area centroid x · px                                      | µm   |
//! | `size_x`     | `(x_max − x_min + 1) · px`                                     | µm   |
//!
//! These reproduce the stored values of real Shape-In files to float32 precision
//! (tested in `tests/it/real_files.rs`).
//!
//! [`FeatureExtractor`] owns the scratch buffers for the hull, so that computing
//! features for one event after another allocates nothing once the buffers have
//! grown to the longest contour seen.

use crate::geometry::{self, Point};
use std::f64::consts::PI;

/// Features of one event. All finite for every contour that [`FeatureExtractor::compute`]
/// accepts.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Features {
    /// Shoelace area of the raw contour, px².
    pub area_msd: f64,
    /// Area of the convex hull, px².
    pub area_cvx: f64,
    /// Hull area in µm² (the paper's A).
    pub area_um: f64,
    /// Hull perimeter, px.
    pub perimeter_cvx: f64,
    /// Deformation D = 1 − circularity of the hull.
    pub deform: f64,
    /// Porosity: hull area / raw area.
    pub area_ratio: f64,
    /// Hull centroid along the flow, µm.
    pub pos_x: f64,
    /// Hull centroid across the flow, µm.
    pub pos_y: f64,
    /// Bounding-box width along the flow, µm.
    pub size_x: f64,
    /// Bounding-box height across the flow, µm.
    pub size_y: f64,
}

impl Features {
    /// Every feature NaN: what the writers store for a contour that has no features
    /// (rejected or degenerate; dclab's check expects NaN there).
    pub const NAN: Features = Features {
        area_msd: f64::NAN,
        area_cvx: f64::NAN,
        area_um: f64::NAN,
        perimeter_cvx: f64::NAN,
        deform: f64::NAN,
        area_ratio: f64::NAN,
        pos_x: f64::NAN,
        pos_y: f64::NAN,
        size_x: f64::NAN,
        size_y: f64::NAN,
    };
}

/// Largest pixel size [`FeatureExtractor::compute`] accepts, µm (RT-DC cameras have
/// ~0.1–1 µm). Up to it every feature of any `i32` contour is finite (areas below 2⁶⁴
/// px² times 10⁶); a larger finite pixel size could give `area_um = inf`.
pub const MAX_PIXEL_SIZE_UM: f64 = 1000.0;

/// Why a contour gives no features. Maps to the reason code `REJECT_CONTOUR`.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ContourError {
    /// Fewer than three distinct points.
    #[error("contour has {0} distinct point(s), at least 3 are needed")]
    TooFewPoints(usize),
    /// All points on one line: the hull has no area.
    #[error("contour points are collinear (hull area 0)")]
    Collinear,
    /// The raw contour encloses no area (e.g. it walks forth and back along a line).
    #[error("raw contour encloses zero area")]
    ZeroArea,
    /// The pixel size is not a positive number of at most [`MAX_PIXEL_SIZE_UM`].
    #[error("pixel size {0} µm is not a positive number of at most {max} µm", max = MAX_PIXEL_SIZE_UM)]
    BadPixelSize(f64),
}

/// Computes [`Features`] from contours, reusing its buffers between events.
#[derive(Debug, Default)]
pub struct FeatureExtractor {
    scratch: Vec<Point>,
    hull: Vec<Point>,
}

impl FeatureExtractor {
    pub fn new() -> Self {
        Self::default()
    }

    /// Pre-sizes the buffers so that contours of up to `max_points` points never
    /// allocate.
    pub fn with_capacity(max_points: usize) -> Self {
        FeatureExtractor {
            scratch: Vec::with_capacity(max_points),
            hull: Vec::with_capacity(max_points),
        }
    }

    /// The convex hull of the last contour computed (counter-clockwise).
    pub fn last_hull(&self) -> &[Point] {
        &self.hull
    }

    /// Features of one contour at pixel size `px` (µm/pixel).
    ///
    /// # Errors
    /// [`ContourError`] for a degenerate contour (fewer than 3 distinct points,
    /// collinear points, zero raw area) or a pixel size that is not in
    /// (0, [`MAX_PIXEL_SIZE_UM`]].
    pub fn compute(&mut self, contour: &[Point], px: f64) -> Result<Features, ContourError> {
        if !(px > 0.0 && px <= MAX_PIXEL_SIZE_UM) {
            return Err(ContourError::BadPixelSize(px));
        }
        // The bounding box (the hull's columns) and the raw area, in one call.
        let ext = geometry::extent(contour);
        geometry::convex_hull_in(contour, &ext, &mut self.scratch, &mut self.hull);
        let hm = geometry::hull_metrics(&self.hull, &ext);
        let area_cvx = hm.area;
        if self.hull.len() < 3 || area_cvx <= 0.0 {
            // The rare degenerate case: count distinct points to say which it is.
            let distinct = geometry::distinct_count(contour, &mut self.scratch);
            return Err(if distinct < 3 {
                ContourError::TooFewPoints(distinct)
            } else {
                ContourError::Collinear
            });
        }
        let area_msd = ext.area2.unsigned_abs() as f64 * 0.5;
        if area_msd <= 0.0 {
            return Err(ContourError::ZeroArea);
        }
        let perimeter_cvx = hm.perimeter;
        let deform = 1.0 - 2.0 * (PI * area_cvx).sqrt() / perimeter_cvx;
        let (cx, cy) = hm.centroid.ok_or(ContourError::Collinear)?;
        let (xmin, xmax, ymin, ymax) = (ext.xmin, ext.xmax, ext.ymin, ext.ymax);
        Ok(Features {
            area_msd,
            area_cvx,
            area_um: area_cvx * px * px,
            perimeter_cvx,
            deform,
            area_ratio: area_cvx / area_msd,
            pos_x: cx * px,
            pos_y: cy * px,
            // In i64: the i32 difference overflows for far apart points.
            size_x: (xmax as i64 - xmin as i64 + 1) as f64 * px,
            size_y: (ymax as i64 - ymin as i64 + 1) as f64 * px,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn pts(v: &[(i32, i32)]) -> Vec<Point> {
        v.iter().map(|&(x, y)| Point::new(x, y)).collect()
    }

    #[test]
    fn square_closed_form() {
        // A 10×10 square: hull = contour, D = 1 − 2·sqrt(100π)/40 = 1 − sqrt(π)/2.
        let sq = pts(&[(0, 0), (10, 0), (10, 10), (0, 10)]);
        let f = FeatureExtractor::new().compute(&sq, 0.5).unwrap();
        assert_eq!(f.area_msd, 100.0);
        assert_eq!(f.area_um, 25.0);
        assert!((f.deform - (1.0 - PI.sqrt() / 2.0)).abs() < 1e-15);
        assert_eq!(f.area_ratio, 1.0);
        assert_eq!(f.pos_x, 2.5);
        assert_eq!(f.size_x, 5.5);
    }

    #[test]
    fn concave_contour_has_porosity_above_one() {
        // An L shape: raw area 3 (three unit cells' worth), hull adds a triangle.
        let l = pts(&[(0, 0), (2, 0), (2, 1), (1, 1), (1, 2), (0, 2)]);
        let f = FeatureExtractor::new().compute(&l, 1.0).unwrap();
        assert_eq!(f.area_msd, 3.0);
        assert_eq!(f.area_cvx, 3.5);
        assert!((f.area_ratio - 3.5 / 3.0).abs() < 1e-15);
    }

    #[test]
    fn degenerate_contours_are_rejected_with_reason() {
        let mut fx = FeatureExtractor::new();
        assert_eq!(
            fx.compute(&pts(&[(1, 1), (1, 1), (2, 2)]), 0.34),
            Err(ContourError::TooFewPoints(2))
        );
        assert_eq!(
            fx.compute(&pts(&[(0, 0), (1, 1), (2, 2), (3, 3)]), 0.34),
            Err(ContourError::Collinear)
        );
        // Walks out and back: hull is a triangle, raw area zero.
        assert_eq!(
            fx.compute(&pts(&[(0, 0), (2, 0), (1, 1), (2, 0)]), 0.34),
            Err(ContourError::ZeroArea)
        );
        assert!(matches!(
            fx.compute(&pts(&[(0, 0), (2, 0), (0, 2)]), 0.0),
            Err(ContourError::BadPixelSize(_))
        ));
        assert!(matches!(
            fx.compute(&[], 0.34),
            Err(ContourError::TooFewPoints(0))
        ));
    }

    proptest! {
        /// For any accepted contour every feature is finite, D is in [0, 1) and the
        /// porosity is ≥ 1 whenever the raw polygon is simple (here: star-shaped
        /// polygons sorted by angle around the origin).
        #[test]
        fn star_polygons_have_sane_features(radii in prop::collection::vec(3i32..40, 8..64)) {
            let n = radii.len();
            let p: Vec<Point> = radii.iter().enumerate().map(|(i, &r)| {
                let t = 2.0 * PI * i as f64 / n as f64;
                Point::new((r as f64 * t.cos()).round() as i32, (r as f64 * t.sin()).round() as i32)
            }).collect();
            if let Ok(f) = FeatureExtractor::new().compute(&p, 0.34) {
                prop_assert!(f.deform >= 0.0 && f.deform < 1.0, "D = {}", f.deform);
                prop_assert!(f.area_ratio >= 1.0 - 1e-12, "porosity {}", f.area_ratio);
                for v in [f.area_msd, f.area_um, f.deform, f.area_ratio, f.pos_x, f.size_x] {
                    prop_assert!(v.is_finite());
                }
            }
        }

        /// Features other than position are invariant under translation and 90° rotations.
        #[test]
        fn shape_features_invariant(radii in prop::collection::vec(3i32..30, 8..40), dx in -500i32..500, dy in -500i32..500) {
            let n = radii.len();
            let p: Vec<Point> = radii.iter().enumerate().map(|(i, &r)| {
                let t = 2.0 * PI * i as f64 / n as f64;
                Point::new((r as f64 * t.cos()).round() as i32, (r as f64 * t.sin()).round() as i32)
            }).collect();
            let t: Vec<Point> = p.iter().map(|q| Point::new(q.x + dx, q.y + dy)).collect();
            let r: Vec<Point> = p.iter().map(|q| Point::new(-q.y, q.x)).collect();
            let mut fx = FeatureExtractor::new();
            if let Ok(a) = fx.compute(&p, 0.34) {
                let b = fx.compute(&t, 0.34).unwrap();
                let c = fx.compute(&r, 0.34).unwrap();
                for (u, v) in [(a, b), (a, c)] {
                    prop_assert!((u.deform - v.deform).abs() < 1e-12);
                    prop_assert!((u.area_um - v.area_um).abs() < 1e-9);
                    prop_assert!((u.area_ratio - v.area_ratio).abs() < 1e-12);
                }
                prop_assert!((b.pos_x - a.pos_x - dx as f64 * 0.34).abs() < 1e-9);
                prop_assert!((b.size_x - a.size_x).abs() < 1e-12);
            }
        }
    }
}
