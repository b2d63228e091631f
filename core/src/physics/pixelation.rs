//! Pixelation correction of the deformation (Herold 2017, arXiv:1704.00572, Eq. 1).
//!
//! A contour on a pixel grid looks deformed even for a perfect circle. The offset
//!
//! ```text
//! Δ(A) = 0.0012 + 0.020·exp(−A·s/7.1) + 0.010·exp(−A·s/38.6) + 0.005·exp(−A·s/296),
//! s = (0.34 / px)²
//! ```
//!
//! with A = `area_um` in µm² and px the pixel size in µm, is subtracted from D. A stiff
//! vesicle's corrected D can be 0 or negative: that is a measurement, not an error.

/// The offset Δ(A) to subtract from the measured D. `area_um` in µm², `pixel_size_um`
/// in µm/pixel. Finite and in [0.0012, 0.0362] for every non-negative area and positive
/// pixel size; a non-finite or non-positive pixel size is treated as the reference
/// 0.34 µm (callers validate the pixel size before).
pub fn pixelation_offset(area_um: f64, pixel_size_um: f64) -> f64 {
    let px = if pixel_size_um.is_finite() && pixel_size_um > 0.0 {
        pixel_size_um
    } else {
        0.34
    };
    let s = (0.34 / px).powi(2);
    let a = area_um.max(0.0) * s;
    0.0012 + 0.020 * (-a / 7.1).exp() + 0.010 * (-a / 38.6).exp() + 0.005 * (-a / 296.0).exp()
}

/// D corrected for pixelation: `deform − Δ(area_um)`.
pub fn corrected_deform(deform: f64, area_um: f64, pixel_size_um: f64) -> f64 {
    deform - pixelation_offset(area_um, pixel_size_um)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The numbers quoted in SCIENCE §3 (to the 6 decimals given there).
    #[test]
    fn science_md_values() {
        for (a, want) in [
            (20.0, 0.013025),
            (50.0, 0.008178),
            (100.0, 0.005516),
            (200.0, 0.003800),
        ] {
            let got = pixelation_offset(a, 0.34);
            assert!((got - want).abs() < 5e-7, "Δ({a}) = {got}, want {want}");
        }
    }

    /// Halving the pixel size is the same as imaging a 4× larger area at 0.34 µm.
    #[test]
    fn pixel_size_scaling() {
        let a = pixelation_offset(100.0, 0.17);
        let b = pixelation_offset(400.0, 0.34);
        assert!((a - b).abs() < 1e-15);
    }

    #[test]
    fn bounds_and_monotone() {
        assert!((pixelation_offset(0.0, 0.34) - 0.0362).abs() < 1e-15);
        assert!((pixelation_offset(1e9, 0.34) - 0.0012).abs() < 1e-15);
        let mut last = f64::INFINITY;
        for i in 0..1000 {
            let d = pixelation_offset(i as f64, 0.34);
            assert!(d < last);
            last = d;
        }
        assert!(pixelation_offset(100.0, f64::NAN).is_finite());
    }
}
