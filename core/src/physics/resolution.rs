//! The measurement error of one event's deformation, and what it does to ln K.
//!
//! Why: a contour on a pixel grid measures D only to about 1e-3 (SCIENCE §3, §8): the
//! pixelation correction removes the *bias* of the grid, not its *scatter*, which
//! depends on where the vesicle's edge falls between pixel centres. For a soft vesicle
//! (D ≈ 0.02) that is a 5 % error in D; for a stiff one (D ≈ 0.004) it is 25 %, and
//! the spread of the measured ln K of a stiff population is then mostly the camera's
//! (issue 15). The deconvolved mixture ([`crate::mixture::deconv`]) needs this error
//! per event.
//!
//! # The model
//! `σ_D(A)² = σ_pix(A)² + σ_shape²`, with the pixelation scatter
//!
//! ```text
//! σ_pix(A) = C · (A / px² / 1000)^(−P),   C = 1.05e-3,  P = 0.60
//! ```
//!
//! (A in µm², px in µm/pixel, so A/px² is the area in pixels), and σ_shape the
//! scatter of the vesicle's own shape (thermal fluctuation, focus, position in the
//! channel), a setting with default [`DEFAULT_SHAPE_SD`] = 3e-4 (the synthetic
//! scenes' value, `simulate` step 4).
//!
//! Where C and P come from: ellipses of known area and deformation rasterised with
//! uniform sub-pixel offsets (pixel centres inside), traced and measured like Shape-In
//! does, pixelation-corrected (SCIENCE §3), then sd of D_corrected − D_true:
//! `cargo run --release --example pixelation_scatter` prints the table. On the
//! 0.34 µm grid, 173–2600 px (20–300 µm²), D 0–0.03: a power law in the pixel area
//! with exponent −0.57 … −0.67 for the four D values (−0.60 over all), 1.0–1.2e-3 at
//! 1000 px²; D changes it little (test `model_matches_measured_scatter`). The scaling
//! is close to that of a perimeter's worth of independent ±½-pixel edge errors
//! averaging out (P = ¾ for a smooth edge, ½ for a lattice-correlated one).
//!
//! # Propagated to ln K
//! `ln K = c − b·ln D` with b = β·√Â (SCIENCE §5), so to first order
//! `σ(ln K) = b·σ_D / D`. That linearisation fails for stiff events (σ_D/D ≈ 0.25 and
//! more; D ≤ 0 has no ln K at all), which is why the deconvolved mixture keeps the
//! error in D and integrates over the true ln K instead ([`crate::mixture::deconv`]).
//! [`ln_k_sd`] gives the first-order value, for reports.

/// Default scatter of a vesicle's own deformation (shape fluctuation, focus).
pub const DEFAULT_SHAPE_SD: f64 = 3e-4;
/// C of the pixelation scatter law (sd of D at 1000 px²).
pub const PIXEL_SD_AT_1000: f64 = 1.05e-3;
/// P of the pixelation scatter law.
pub const PIXEL_SD_EXPONENT: f64 = 0.60;

/// sd of the pixelation-corrected D from the pixel grid alone, for an event of area
/// `area_um` (µm²) at pixel size `pixel_size_um` (µm). Finite and > 0 for finite
/// positive inputs (the area is floored at 1 pixel).
pub fn pixelation_sd(area_um: f64, pixel_size_um: f64) -> f64 {
    let a_px = (area_um / (pixel_size_um * pixel_size_um)).max(1.0);
    PIXEL_SD_AT_1000 * (a_px / 1000.0).powf(-PIXEL_SD_EXPONENT)
}

/// Total measurement sd of one event's corrected D: pixel grid and shape scatter
/// `shape_sd` combined in quadrature.
pub fn deform_sd(area_um: f64, pixel_size_um: f64, shape_sd: f64) -> f64 {
    let p = pixelation_sd(area_um, pixel_size_um);
    (p * p + shape_sd * shape_sd).sqrt()
}

/// First-order sd of the direct law's ln K for an event of corrected D `deform`, area
/// `area_um` in a channel of width `channel_width_um`, D error `sd_d`, law exponent
/// `beta`: `β·√Â·σ_D/D`. `None` for D ≤ 0 (no ln K to speak of).
pub fn ln_k_sd(
    deform: f64,
    area_um: f64,
    channel_width_um: f64,
    sd_d: f64,
    beta: f64,
) -> Option<f64> {
    (deform > 0.0)
        .then(|| beta * (area_um / (channel_width_um * channel_width_um)).sqrt() * sd_d / deform)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::FeatureExtractor;
    use crate::physics::pixelation_offset;
    use crate::rng::Rng;
    use crate::simulate::{ellipse_axes_px, ellipse_mask};
    use crate::trace::Tracer;

    /// The law against scatter measured afresh on the simulator's rasteriser and the
    /// tracer: within 30 % at every area (the measured sd itself has a 5 % standard
    /// error at 300 placements, and the D dependence adds ±15 %).
    #[test]
    fn model_matches_measured_scatter() {
        let px = 0.34;
        let mut rng = Rng::new(99);
        let (mut tracer, mut fx) = (Tracer::new(), FeatureExtractor::new());
        let (mut frame, mut contour) = (Vec::new(), Vec::new());
        for &area in &[40.0, 90.0, 180.0, 300.0] {
            let mut e = Vec::new();
            for i in 0..300 {
                let d = [0.0, 0.004, 0.015][i % 3];
                let (a, b) = ellipse_axes_px(area, d, px);
                ellipse_mask(125.0 + rng.uniform(), 40.0 + rng.uniform(), a, b).paint(&mut frame);
                tracer.trace(&frame, 250, 80, &mut contour).unwrap();
                let f = fx.compute(&contour, px).unwrap();
                e.push(f.deform - pixelation_offset(f.area_um, px) - d);
            }
            let n = e.len() as f64;
            let m = e.iter().sum::<f64>() / n;
            let sd = (e.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
            let model = pixelation_sd(area, px);
            eprintln!("A {area} µm²: measured sd {sd:.3e}, model {model:.3e}");
            assert!(
                (sd / model - 1.0).abs() < 0.30,
                "A {area}: measured {sd:.3e} vs model {model:.3e}"
            );
        }
    }

    #[test]
    fn closed_forms() {
        // At 1000 px² the law's constant; quadrature with the shape term.
        let a = 1000.0 * 0.34 * 0.34;
        assert!((pixelation_sd(a, 0.34) - PIXEL_SD_AT_1000).abs() < 1e-15);
        assert!(
            (deform_sd(a, 0.34, 3e-4) - (PIXEL_SD_AT_1000.powi(2) + 9e-8).sqrt()).abs() < 1e-15
        );
        // Twice the pixel size: the same area has a quarter of the pixels.
        assert!((pixelation_sd(a, 0.68) / pixelation_sd(a, 0.34) - 4f64.powf(0.6)).abs() < 1e-12);
        // β√Â σ/D: A = 100 µm², L = 20 µm → √Â = 0.5.
        assert!((ln_k_sd(0.004, 100.0, 20.0, 1e-3, 2.16).unwrap() - 0.27).abs() < 1e-12);
        assert_eq!(ln_k_sd(0.0, 100.0, 20.0, 1e-3, 2.16), None);
        assert!(pixelation_sd(0.0, 0.34).is_finite() && pixelation_sd(0.0, 0.34) > 0.0);
    }
}
