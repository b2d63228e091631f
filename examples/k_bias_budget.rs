//! Where the direct law's K of simulated vesicles departs from their true K, term by
//! term: `cargo run --release --example k_bias_budget -- [N] [SEED]`.
//!
//! For each vesicle class of `dopc`, `smchol` and `mixed`, over the events whose
//! contour gives features, the error of ln K (direct law on the corrected D and the
//! hull area, as `analyze` computes it) against the true ln K, split into
//! * **area**: the law on the true D with the measured hull area, against the law on
//!   the true D and true area. The hull of the traced boundary runs through the
//!   centres of the boundary pixels, inside the shape, so the hull area is short of
//!   the true area by about half a pixel times the perimeter;
//! * **D**: the law on the measured corrected D with the true area, against the true D
//!   (the pixelation correction's residual and the scatter, through the curved ln);
//! * **sim**: the simulator's own shape scatter (`SIGMA_D`, clamped at D ≥ 0): the law
//!   on the shape's true D against the vesicle's true K.
//!
//! Beside them the **lattice area**: the number of pixel centres inside the hull,
//! `A_cvx + B/2 + 1` by Pick's theorem (B the lattice points on the hull's edges). For
//! the Gauss digitisation of a convex shape these are exactly the shape's pixels, and
//! over a uniform sub-pixel offset their expected count is the shape's area, so it
//! is an unbiased area estimate; the last columns give the area's and ln K's error
//! with it.
//!
//! Measured (20 000 events, seed 3, 2026-12-17), mean / median error of ln K:
//!
//! | class | total | area | D | lattice area, rel. | total with lattice area |
//! |---|---|---|---|---|---|
//! | dopc soft | −0.031 / −0.040 | −0.056 | +0.025 / +0.013 | +0.0000 | +0.026 / +0.013 |
//! | smchol stiff | +0.092 / −0.018 | −0.091 | +0.145 / +0.040 | +0.0000 | +0.184 / +0.064 |
//! | mixed soft | −0.041 / −0.041 | −0.050 | +0.008 / +0.006 | +0.0000 | +0.009 / +0.006 |
//! | mixed stiff | +0.088 / −0.029 | −0.091 | +0.145 / +0.038 | +0.0000 | +0.181 / +0.052 |
//!
//! The hull area is 2.9 % short in the median; the law's K goes as Â^(1.75…2.8) here,
//! so that alone puts K 5 % (soft) to 9 % (stiff) low. The corrected D is
//! 1.1e-4 short in the median (SCIENCE §8: "below 1e-4"), which is +5 % in K at a stiff
//! vesicle's D ≈ 0.002. This is what holds the population means of issue 15 1–6 %
//! below the truth: it is in the features, before any mixture.
//!
//! The same through the whole batch method (`examples/deconv_truth.rs`, 20 seeds ×
//! 2000 events, deconvolved, exp(mean ln K) of each vesicle class against the true
//! classes'): with the hull area (what Shape-In stores and the paper uses) the soft
//! classes come out 2.6–6.0 % low (mixed, mean −4.5 %) and the stiff −5.8 … +0.8 %;
//! with the lattice area in its place (`deconv_truth … lattice`) the soft classes are
//! within 2 % on 39 of 40 (dopc −0.7 … +1.2 %, mixed −1.1 … +2.2 %), and the stiff
//! ones +1.5 … +8.7 % (mean +4.2 %): what is left is the pixelation correction's
//! residual in D.

use guvsort::features::FeatureExtractor;
use guvsort::geometry::convex_hull;
use guvsort::physics::laws::ln_scale;
use guvsort::physics::{pixelation_offset, DirectLaw};
use guvsort::simulate::{simulate, Scene, PIXEL_SIZE_UM};

fn gcd(a: i64, b: i64) -> i64 {
    if b == 0 {
        a
    } else {
        gcd(b, a % b)
    }
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[s.len() / 2]
}

fn main() {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let n: usize = a.first().map_or(20_000, |s| s.parse().expect("N"));
    let seed: u64 = a.get(1).map_or(3, |s| s.parse().expect("SEED"));
    let law = DirectLaw::default();
    let px = PIXEL_SIZE_UM;
    println!("class\tn\ttotal_mean\ttotal_med\tarea\tD_mean\tD_med\tsim\thull_area_rel_med\tD_err_med\tlattice_area_rel_mean\tlattice_total_mean\tlattice_total_med");
    for scene in [Scene::Dopc, Scene::SmChol, Scene::Mixed] {
        let s = simulate(scene, n, seed);
        let sc = ln_scale(s.viscosity_mpa_s, s.params.flow_rate_ul_s, 20.0);
        let lk = |d: f64, a: f64| law.ln_k(d, a, 20.0, sc).ln_k;
        let mut fx = FeatureExtractor::new();
        let (mut scratch, mut hull) = (Vec::new(), Vec::new());
        for class in [1u8, 2] {
            let mut r: [Vec<f64>; 8] = Default::default();
            for (i, e) in s.events.iter().enumerate() {
                if e.true_class != class {
                    continue;
                }
                let f = s.features(&mut fx, i);
                if !f.deform.is_finite() {
                    continue;
                }
                let d = f.deform - pixelation_offset(f.area_um, px);
                let (t, dt, at) = (e.true_k.ln(), e.true_deform, e.true_area_um);
                convex_hull(&e.contour, &mut scratch, &mut hull);
                let b: i64 = (0..hull.len())
                    .map(|k| {
                        let (p, q) = (hull[k], hull[(k + 1) % hull.len()]);
                        gcd((q.x - p.x).abs() as i64, (q.y - p.y).abs() as i64)
                    })
                    .sum();
                let lattice = (f.area_cvx + b as f64 / 2.0 + 1.0) * px * px;
                r[0].push(lk(d, f.area_um) - t);
                r[1].push(lk(dt, f.area_um) - lk(dt, at));
                r[2].push(lk(d, at) - lk(dt, at));
                r[3].push(lk(dt, at) - t);
                r[4].push(f.area_um / at - 1.0);
                r[5].push(d - dt);
                r[6].push(lattice / at - 1.0);
                r[7].push(lk(d, lattice) - t);
            }
            if r[0].is_empty() {
                continue;
            }
            println!(
                "{} {class}\t{}\t{:+.4}\t{:+.4}\t{:+.4}\t{:+.4}\t{:+.4}\t{:+.4}\t{:+.4}\t{:+.2e}\t{:+.4}\t{:+.4}\t{:+.4}",
                scene.name(),
                r[0].len(),
                mean(&r[0]),
                median(&r[0]),
                mean(&r[1]),
                mean(&r[2]),
                median(&r[2]),
                mean(&r[3]),
                median(&r[4]),
                median(&r[5]),
                mean(&r[6]),
                mean(&r[7]),
                median(&r[7]),
            );
        }
    }
}
