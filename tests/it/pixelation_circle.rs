//! A rasterised circle's deformation is the pixelation offset Δ(A) of Herold 2017
//! (SCIENCE §3), within the scatter of sub-pixel placement: the circle is a disk mask
//! (the simulator's rasteriser, pixel centres inside) at a sub-pixel centre, traced as
//! Shape-In does and measured as a contour.

use guvsort::features::FeatureExtractor;
use guvsort::physics::pixelation_offset;
use guvsort::simulate::ellipse_mask;
use guvsort::trace::Tracer;

#[test]
fn rasterised_circle_deformation_is_the_pixelation_offset() {
    let px = 0.34;
    let mut tracer = Tracer::default();
    let mut fx = FeatureExtractor::new();
    let mut contour = Vec::new();
    // A deterministic low-discrepancy set of sub-pixel centres.
    let offsets: Vec<(f64, f64)> = (0..64)
        .map(|i| ((i as f64 * 0.618_034) % 1.0, (i as f64 * 0.414_214) % 1.0))
        .collect();
    for r in [6.0, 9.0, 13.0, 18.0, 25.0, 34.0] {
        let mut ds = Vec::new();
        let mut area = 0.0;
        for &(ox, oy) in &offsets {
            let mask = ellipse_mask(120.0 + ox, 40.0 + oy, r, r);
            tracer
                .trace(&mask.data, mask.width, mask.height, &mut contour)
                .expect("one blob");
            let f = fx.compute(&contour, px).expect("features");
            ds.push(f.deform);
            area += f.area_um / offsets.len() as f64;
        }
        let n = ds.len() as f64;
        let mean = ds.iter().sum::<f64>() / n;
        let sd = (ds.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        let delta = pixelation_offset(area, px);
        println!("r {r:>4} px: A {area:7.1} µm², D mean {mean:.5} sd {sd:.5}, Δ(A) {delta:.5}");
        for d in &ds {
            assert!(*d >= 0.0 && *d < 0.2, "r {r}: D {d}");
        }
        // Within one standard deviation of the placement scatter (measured: 0.1–0.4 sd
        // for r ≥ 9 px, 0.36 sd at 6 px); Δ of a wrong pixel-size scaling or of D
        // itself uncorrected would be off by several.
        assert!(
            (mean - delta).abs() < sd,
            "r {r} px: mean D {mean:.5} ± {sd:.5} vs Δ(A) {delta:.5}"
        );
    }
}
