//! Times the deconvolved fit on a simulated `mixed` scene: `cargo run --release
//! --example deconv_timing -- [N] [SEED]` (each start at three tolerances, then the
//! whole fit as `analyze` runs it on one thread and on every core).
use guvsort::analysis::{self, AnalysisConfig};
use guvsort::measurement::{Measurement, Overrides};
use guvsort::mixture::model::{fit_events, FitEvent};
use guvsort::mixture::{deconv, Components, DeconvOptions, DeformObs, FitOptions, MixtureKind};
use guvsort::simulate::{simulate, Scene};
use std::time::Instant;

fn main() {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let n: usize = a.first().map_or(2000, |s| s.parse().unwrap());
    let seed: u64 = a.get(1).map_or(1, |s| s.parse().unwrap());
    let sim = simulate(Scene::Mixed, n, seed);
    let meas = Measurement::resolve(&sim.meta, &Overrides::default()).unwrap();
    let feats = analysis::measure(
        sim.events.iter().map(|e| e.contour.as_slice()),
        meas.pixel_size_um,
    );
    let cfg = AnalysisConfig {
        components: Components::Fixed(3),
        ..AnalysisConfig::default()
    };
    let ln_scale = meas.ln_scale();
    let mut fe = Vec::new();
    for m in feats.iter().flatten() {
        let (dc, k, rej) = analysis::per_event(m, &meas, ln_scale, &cfg);
        if rej.is_some() {
            continue;
        }
        let sd = guvsort::physics::resolution::deform_sd(m.area_um, meas.pixel_size_um, 3e-4);
        let obs = DeformObs::new(
            &cfg.direct_law,
            dc,
            m.area_um,
            meas.channel_width_um,
            ln_scale,
            sd,
        )
        .unwrap();
        fe.push(FitEvent {
            ln_k: k.ln_k,
            censored: k.censored(),
            obs,
        });
    }
    let x: Vec<f64> = fe.iter().filter(|e| !e.censored).map(|e| e.ln_k).collect();
    let opts = FitOptions {
        components: Components::Fixed(3),
        ..FitOptions::default()
    };
    let t = Instant::now();
    let plain = guvsort::mixture::fit(&x, &opts).unwrap();
    println!(
        "plain fit: {:.1} ms, {} iter, ll {:.6} {:?}",
        t.elapsed().as_secs_f64() * 1e3,
        plain.n_iter,
        plain.log_likelihood,
        plain.model
    );
    let obs: Vec<DeformObs> = fe.iter().map(|e| e.obs).collect();
    let starts = deconv::default_starts(&obs, 3, Some(&plain.model));
    for (i, s) in starts.iter().enumerate() {
        for tol in [1e-9, 1e-7, 1e-6] {
            let t = Instant::now();
            let r = deconv::fit_from_starts(
                &obs,
                std::slice::from_ref(s),
                &DeconvOptions {
                    tol,
                    ..DeconvOptions::default()
                },
            )
            .unwrap();
            println!(
                "deconv start {i} tol {tol:e}: {:.1} ms, {} steps, ll {:.8} {:?}",
                t.elapsed().as_secs_f64() * 1e3,
                r.n_iter,
                r.log_likelihood,
                r.model
            );
        }
    }
    // What `analyze` runs, on 1 thread and on the machine's cores (same result).
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mut fitted = None;
    for threads in [1, cores] {
        let t = Instant::now();
        let f = fit_events(
            MixtureKind::Deconvolved,
            &fe,
            &opts,
            &DeconvOptions {
                threads,
                ..DeconvOptions::default()
            },
        )
        .unwrap();
        println!(
            "fit_events deconvolved, {threads} thread(s): {:.1} ms ll {:.8}",
            t.elapsed().as_secs_f64() * 1e3,
            f.log_likelihood
        );
        fitted = Some(f);
    }
    let f = fitted.expect("fitted");
    let t = Instant::now();
    let mut q = [0.0; 8];
    let (mut eu, mut vu) = ([0.0; 8], [0.0; 8]);
    let mut acc = 0.0;
    for _ in 0..20 {
        for o in &obs {
            acc += deconv::posteriors(
                o,
                f.model.weights(),
                f.model.means(),
                f.model.sds(),
                &mut q[..3],
                &mut eu[..3],
                &mut vu[..3],
            )
            .1;
        }
    }
    println!(
        "posteriors: {:.0} ns/event ({acc:.1})",
        t.elapsed().as_secs_f64() * 1e9 / (20 * obs.len()) as f64
    );
}
