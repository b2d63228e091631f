//! The deconvolved mixture against the simulator's truth, over seeds: per vesicle
//! class the fitted sd and mean of ln K against those of the true K of the events the
//! batch put in that class, the plain mixture beside it, classification against the
//! truth (over all events, the outlier class included, and over the vesicle events
//! alone; for both models), and the number of components `auto` picks. `cargo run --release --example
//! deconv_truth -- [SEEDS] [N] [lattice]`.
//!
//! Beside each model's classification, its **oracle**: the same classifier (the
//! model's posterior, most probable class) with parameters fitted to each true class
//! alone (one component per class on that class's events, weights the classes'
//! shares). That is the model with the truth's decomposition and nothing left to
//! estimate but each class's own mean and sd, so a fit of the mixture cannot expect
//! to classify better: what it misses is the overlap of the classes' measured values,
//! not the fit. Measured (20 seeds × 2000 events, deconvolved, vesicle events): on
//! `mixed` the oracle gets 98.49–99.27 % (median 98.93 %) and the fit 98.21–99.38 %
//! (median 98.99 %, within 0.2 points of the oracle on 17 seeds); on `dopc` the oracle
//! gets ≥ 99.4 % on 19 seeds, the fit on 18; on `smchol` both on all 20.
//!
//! `lattice`: each event's area is replaced by the lattice count of its hull (the
//! unbiased area of `examples/k_bias_budget.rs`) before the analysis, its corrected D
//! kept as it was (the pixelation correction still reads the hull area). An
//! experiment on where the population means' bias comes from, not an analysis mode.
use guvsort::analysis::{self, AnalysisConfig, Role};
use guvsort::geometry::{convex_hull, Point};
use guvsort::measurement::{Measurement, Overrides};
use guvsort::mixture::model::{classify, fit_events, FitEvent};
use guvsort::mixture::{Components, DeconvOptions, FitOptions, Gmm, MixtureKind, MAX_COMPONENTS};
use guvsort::physics::pixelation_offset;
use guvsort::simulate::{simulate, Scene};

fn gcd(a: i64, b: i64) -> i64 {
    if b == 0 {
        a
    } else {
        gcd(b, a % b)
    }
}

/// `m` with the lattice-count area of `contour`'s hull and the same corrected D.
fn with_lattice_area(m: &mut analysis::Measured, contour: &[Point], px: f64) {
    let (mut scratch, mut hull) = (Vec::new(), Vec::new());
    convex_hull(contour, &mut scratch, &mut hull);
    let b: i64 = (0..hull.len())
        .map(|k| {
            let (p, q) = (hull[k], hull[(k + 1) % hull.len()]);
            gcd((q.x - p.x).abs() as i64, (q.y - p.y).abs() as i64)
        })
        .sum();
    let lattice = m.area_um + (b as f64 / 2.0 + 1.0) * px * px;
    m.deform += pixelation_offset(lattice, px) - pixelation_offset(m.area_um, px);
    m.area_um = lattice;
}

/// The events `analyze` fitted, as its models see them ([`analysis::fit_event`]),
/// with each one's true class.
fn fit_events_of(
    r: &analysis::Analysis,
    meas: &Measurement,
    cfg: &AnalysisConfig,
    true_class: impl Fn(usize) -> usize,
) -> Vec<(FitEvent, usize)> {
    r.per_event
        .iter()
        .filter(|e| e.class.is_some())
        .map(|e| (analysis::fit_event(e, meas, cfg), true_class(e.index)))
        .collect()
}

/// The oracle classification of `evs` by `kind` (module docs): (all events, vesicle
/// events), or `None` when a true class has too few events to fit.
fn oracle(kind: MixtureKind, evs: &[(FitEvent, usize)]) -> Option<(f64, f64)> {
    let mut classes: Vec<usize> = evs.iter().map(|e| e.1).collect();
    classes.sort_unstable();
    classes.dedup();
    let (mut w, mut m, mut sd) = (Vec::new(), Vec::new(), Vec::new());
    for &t in &classes {
        let own: Vec<FitEvent> = evs.iter().filter(|e| e.1 == t).map(|e| e.0).collect();
        let one = FitOptions {
            components: Components::Fixed(1),
            ..FitOptions::default()
        };
        let f = fit_events(kind, &own, &one, &DeconvOptions::default()).ok()?;
        w.push(own.len() as f64);
        m.push(f.model.means()[0]);
        sd.push(f.model.sds()[0]);
    }
    // In true-class order: component j stands for classes[j] (no sorting). The plain
    // model puts a censored event in its last (stiffest) component, so the classes
    // must come in increasing mean, as they do in every scene (outliers the softest).
    assert!(
        m.windows(2).all(|p| p[0] < p[1]),
        "true classes not in mean order: {m:?}"
    );
    let g = Gmm::new_labelled(w, m, sd).ok()?;
    let mut post = [0.0; MAX_COMPONENTS];
    let (mut right, mut right_ves, mut ves) = (0usize, 0usize, 0usize);
    for (fe, t) in evs {
        let ok = classes[classify(kind, &g, fe, &mut post)] == *t;
        right += usize::from(ok);
        if *t != 0 {
            ves += 1;
            right_ves += usize::from(ok);
        }
    }
    Some((
        right as f64 / evs.len() as f64,
        right_ves as f64 / ves.max(1) as f64,
    ))
}

fn main() {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let seeds: u64 = a.first().map_or(20, |s| s.parse().unwrap());
    let n: usize = a.get(1).map_or(2000, |s| s.parse().unwrap());
    let lattice = a.get(2).is_some_and(|s| s == "lattice");
    for scene in [Scene::Mixed, Scene::Dopc, Scene::SmChol] {
        let k_true = if scene == Scene::Mixed { 3 } else { 2 };
        let (mut worst_sd, mut worst_mean, mut auto_ok, mut worst_class) =
            (0.0f64, 0.0f64, 0, 1.0f64);
        let mut worst_plain_sd = 0.0f64;
        // Classification of the plain mixture, and over vesicle events only (true class
        // 1 or 2), for each model: worst seed, and seeds where the deconvolved is at
        // least as good as the plain mixture.
        let (mut worst_plain_class, mut worst_ves, mut worst_plain_ves) = (1.0f64, 1.0f64, 1.0f64);
        let mut not_worse = 0;
        // The oracles' worst seeds (module docs), deconvolved then plain.
        let (mut worst_oracle, mut worst_oracle_ves) = ([1.0f64; 2], [1.0f64; 2]);
        for seed in 0..seeds {
            let sim = simulate(scene, n, seed);
            let meas = Measurement::resolve(&sim.meta, &Overrides::default()).unwrap();
            let mut feats = analysis::measure(
                sim.events.iter().map(|e| e.contour.as_slice()),
                meas.pixel_size_um,
            );
            if lattice {
                for (f, e) in feats.iter_mut().zip(&sim.events) {
                    if let Ok(m) = f {
                        with_lattice_area(m, &e.contour, meas.pixel_size_um);
                    }
                }
            }
            let mut line = format!("{} seed {seed:>2}:", scene.name());
            let mut class_by_model = [0.0f64; 2];
            for model in [MixtureKind::Deconvolved, MixtureKind::Plain] {
                let cfg = AnalysisConfig {
                    components: Components::Fixed(k_true),
                    mixture: model,
                    ..AnalysisConfig::default()
                };
                let r = analysis::analyze(&feats, &meas, &cfg).unwrap();
                let (mut right, mut total) = (0usize, 0usize);
                let (mut right_ves, mut total_ves) = (0usize, 0usize);
                for (c, p) in r.populations.iter().enumerate() {
                    if p.role != Role::Vesicle {
                        continue;
                    }
                    // The true class this population stands for: the majority of its events.
                    let members: Vec<usize> = r
                        .per_event
                        .iter()
                        .filter(|e| e.class == Some(c))
                        .map(|e| e.index)
                        .collect();
                    let mut counts = [0usize; 3];
                    for &i in &members {
                        counts[sim.events[i].true_class as usize] += 1;
                    }
                    let tc = (1..3).max_by_key(|&t| counts[t]).unwrap();
                    let tl: Vec<f64> = sim
                        .events
                        .iter()
                        .filter(|e| e.true_class as usize == tc)
                        .map(|e| e.true_k.ln())
                        .collect();
                    let m = tl.iter().sum::<f64>() / tl.len() as f64;
                    let sd =
                        (tl.iter().map(|v| (v - m).powi(2)).sum::<f64>() / tl.len() as f64).sqrt();
                    let e_sd = p.lnk_sd / sd - 1.0;
                    let e_mean = p.lnk_mean.exp() / m.exp() - 1.0;
                    line += &format!(
                        " {}[{c}] sd {:.3}/{sd:.3} ({:+.0}%) meas {:.3} mean {:+.1}%",
                        model.name(),
                        p.lnk_sd,
                        100.0 * e_sd,
                        p.lnk_sd_measured.unwrap_or(f64::NAN),
                        100.0 * e_mean
                    );
                    if model == MixtureKind::Deconvolved {
                        worst_sd = worst_sd.max(e_sd.abs());
                        worst_mean = worst_mean.max(e_mean.abs());
                    } else {
                        worst_plain_sd = worst_plain_sd.max(e_sd.abs());
                    }
                }
                for e in &r.per_event {
                    if let Some(c) = e.class {
                        let tc = sim.events[e.index].true_class as usize;
                        // class index of a vesicle population = its true class for k_true components (sorted by mean)
                        let want = if k_true == 3 {
                            tc
                        } else if tc == 0 {
                            0
                        } else {
                            1
                        };
                        total += 1;
                        right += usize::from(c == want);
                        if tc != 0 {
                            total_ves += 1;
                            right_ves += usize::from(c == want);
                        }
                    }
                }
                let (all, ves) = (
                    right as f64 / total as f64,
                    right_ves as f64 / total_ves.max(1) as f64,
                );
                if model == MixtureKind::Deconvolved {
                    worst_class = worst_class.min(all);
                    worst_ves = worst_ves.min(ves);
                    class_by_model[0] = all;
                } else {
                    worst_plain_class = worst_plain_class.min(all);
                    worst_plain_ves = worst_plain_ves.min(ves);
                    class_by_model[1] = all;
                }
                let evs = fit_events_of(&r, &meas, &cfg, |i| sim.events[i].true_class as usize);
                let (o_all, o_ves) = oracle(model, &evs).expect("every true class can be fitted");
                let o = usize::from(model == MixtureKind::Plain);
                worst_oracle[o] = worst_oracle[o].min(o_all);
                worst_oracle_ves[o] = worst_oracle_ves[o].min(o_ves);
                line += &format!(
                    " class {all:.4} (vesicles {ves:.4}), oracle {o_all:.4} (vesicles {o_ves:.4});"
                );
            }
            not_worse += usize::from(class_by_model[0] >= class_by_model[1]);
            let cfg = AnalysisConfig {
                components: Components::Auto { max: 4 },
                ..AnalysisConfig::default()
            };
            let r = analysis::analyze(&feats, &meas, &cfg).unwrap();
            let k = r.populations.len();
            auto_ok += usize::from(k == k_true);
            line += &format!(" auto k {k}");
            println!("{line}");
        }
        println!("SUMMARY {}: deconvolved worst |sd err| {:.1}%, worst |mean err| {:.2}% (K), plain worst |sd err| {:.0}%, auto right {auto_ok}/{seeds}, worst classification {:.4} (vesicles {:.4}), plain {:.4} (vesicles {:.4}), deconvolved at least as good as plain on {not_worse}/{seeds} seeds; oracle worst: deconvolved {:.4} (vesicles {:.4}), plain {:.4} (vesicles {:.4})", scene.name(), 100.0 * worst_sd, 100.0 * worst_mean, 100.0 * worst_plain_sd, worst_class, worst_ves, worst_plain_class, worst_plain_ves, worst_oracle[0], worst_oracle_ves[0], worst_oracle[1], worst_oracle_ves[1]);
    }
}
