//! The deconvolved fit of simulated scenes, one line per (scene, k, seed), for A/B
//! comparisons of the optimum and the time: `cargo run --release -p guvsort-core --example
//! deconv_compare -- SCENES N SEEDS K [THREADS [TOL [MAX_ITER]]]` with SCENES a comma list (`mixed,dopc`),
//! SEEDS `first..last` (inclusive) and K a comma list of component counts. Each line:
//! scene, k, seed, events, mean log-likelihood, EM steps, milliseconds of the deconvolved
//! fit (starts as `analyze` makes them; CPU time of the thread with one thread), and the components (weight, mean, sd).
use guvsort_core::analysis::{self, AnalysisConfig};
use guvsort_core::measurement::{Measurement, Overrides};
use guvsort_core::mixture::{deconv, Components, DeconvOptions, DeformObs, FitOptions};
use guvsort_core::simulate::{simulate, Scene};
use std::time::Instant;

fn main() {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let scenes: Vec<Scene> = a
        .first()
        .map_or("mixed", |s| s.as_str())
        .split(',')
        .map(|s| {
            *Scene::ALL
                .iter()
                .find(|c| c.name() == s)
                .unwrap_or_else(|| panic!("unknown scene {s}"))
        })
        .collect();
    let n: usize = a.get(1).map_or(2000, |s| s.parse().unwrap());
    let (s0, s1) = a.get(2).map_or((1, 1), |s| {
        let (x, y) = s.split_once("..").unwrap_or((s, s));
        (x.parse::<u64>().unwrap(), y.parse::<u64>().unwrap())
    });
    let ks: Vec<usize> = a
        .get(3)
        .map_or("3", |s| s.as_str())
        .split(',')
        .map(|s| s.parse().unwrap())
        .collect();
    let threads: usize = a.get(4).map_or(1, |s| s.parse().unwrap());
    // Tolerance and step limit of the fit (defaults: the library's).
    let tol: f64 = a
        .get(5)
        .map_or(DeconvOptions::default().tol, |s| s.parse().unwrap());
    let max_iter: usize = a
        .get(6)
        .map_or(DeconvOptions::default().max_iter, |s| s.parse().unwrap());
    for &scene in &scenes {
        for seed in s0..=s1 {
            let sim = simulate(scene, n, seed);
            let meas = Measurement::resolve(&sim.meta, &Overrides::default()).unwrap();
            let feats = analysis::measure(
                sim.events.iter().map(|e| e.contour.as_slice()),
                meas.pixel_size_um,
            );
            let cfg = AnalysisConfig::default();
            let ln_scale = meas.ln_scale();
            let (mut x, mut obs) = (Vec::new(), Vec::new());
            for m in feats.iter().flatten() {
                let (dc, k, rej) = analysis::per_event(m, &meas, ln_scale, &cfg);
                if rej.is_some() {
                    continue;
                }
                let sd = guvsort_core::physics::resolution::deform_sd(
                    m.area_um,
                    meas.pixel_size_um,
                    3e-4,
                );
                obs.push(
                    DeformObs::new(
                        &cfg.direct_law,
                        dc,
                        m.area_um,
                        meas.channel_width_um,
                        ln_scale,
                        sd,
                    )
                    .unwrap(),
                );
                if !k.censored() {
                    x.push(k.ln_k);
                }
            }
            for &k in &ks {
                let plain = guvsort_core::mixture::fit(
                    &x,
                    &FitOptions {
                        components: Components::Fixed(k),
                        ..FitOptions::default()
                    },
                )
                .ok()
                .map(|r| r.model);
                let starts = deconv::default_starts(&obs, k, plain.as_ref());
                let (t, c) = (Instant::now(), cpu_ms());
                let r = deconv::fit_from_starts(
                    &obs,
                    &starts,
                    &DeconvOptions {
                        threads,
                        tol,
                        max_iter,
                        ..DeconvOptions::default()
                    },
                )
                .unwrap();
                // CPU time of this thread with one thread (the machine is shared: wall
                // time measures the neighbours too), else wall time.
                let ms = if threads == 1 {
                    cpu_ms() - c
                } else {
                    t.elapsed().as_secs_f64() * 1e3
                };
                let comps: Vec<String> = (0..r.model.n_components())
                    .map(|j| {
                        format!(
                            "{:.6}/{:.6}/{:.6}",
                            r.model.weights()[j],
                            r.model.means()[j],
                            r.model.sds()[j]
                        )
                    })
                    .collect();
                println!(
                    "{} {k} {seed} {} {:.10} {} {ms:.1} {} {}",
                    scene.name(),
                    obs.len(),
                    r.log_likelihood,
                    r.n_iter,
                    r.converged,
                    comps.join(" ")
                );
            }
        }
    }
}

/// CPU time of the calling thread (ms).
fn cpu_ms() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid timespec for the call to write.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as f64 * 1e3 + ts.tv_nsec as f64 * 1e-6
}
