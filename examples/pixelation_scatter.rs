//! Measures the scatter of the pixelation-corrected deformation of traced ellipses as a
//! function of area and deformation: the data behind `physics::resolution` (the
//! per-event measurement error of D and of ln K).
//!
//! `cargo run --release --example pixelation_scatter` prints, per area bin and D bin,
//! the mean and sd of `D_corrected − D_true` over random sub-pixel placements.

use guvsort::features::FeatureExtractor;
use guvsort::physics::pixelation_offset;
use guvsort::rng::Rng;
use guvsort::simulate::{ellipse_axes_px, ellipse_mask};
use guvsort::trace::Tracer;

fn main() {
    let px = 0.34;
    let mut rng = Rng::new(42);
    let (mut tracer, mut fx) = (Tracer::new(), FeatureExtractor::new());
    let (mut frame, mut contour) = (Vec::new(), Vec::new());
    let areas = [20.0, 40.0, 60.0, 90.0, 130.0, 180.0, 225.0, 300.0];
    let ds = [0.0, 0.003, 0.01, 0.03];
    println!("area_um\tarea_px\tD_true\tn\tmean_err\tsd_err");
    for &a in &areas {
        for &d in &ds {
            let mut e = Vec::new();
            for _ in 0..800 {
                let area = a * (1.0 + 0.05 * (rng.uniform() - 0.5));
                let (ax, bx) = ellipse_axes_px(area, d, px);
                let (cx, cy) = (125.0 + rng.uniform(), 40.0 + rng.uniform());
                ellipse_mask(cx, cy, ax, bx).paint(&mut frame);
                tracer.trace(&frame, 250, 80, &mut contour).unwrap();
                let f = fx.compute(&contour, px).unwrap();
                e.push(f.deform - pixelation_offset(f.area_um, px) - d);
            }
            let n = e.len() as f64;
            let m = e.iter().sum::<f64>() / n;
            let sd = (e.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
            println!(
                "{a}\t{:.0}\t{d}\t{}\t{m:.2e}\t{sd:.3e}",
                a / (px * px),
                e.len()
            );
        }
    }
}
