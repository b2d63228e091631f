//! Wall-clock time of the batch EM (`guvsort::mixture::fit`) on ln K-like data, for the
//! numbers in `core/src/mixture/batch.rs` and the bench report.
//!
//! `cargo run --release --no-default-features --example em_timing [-- [--dump DIR] VALUES.txt ...]`
//!
//! `--dump DIR` writes the ridge values to DIR/ridge_5000.txt and DIR/ridge_20000.txt
//! (for `scripts/bench_sklearn_em.py`) and exits.
//!
//! Without arguments it fits simulated values of the flat 3-component ridge
//! (0.04·N(−2.9, 0.55) + 0.48·N(−1.5, 0.3) + 0.48·N(1.0, 0.6), seed 1) at n = 5 000 and
//! 20 000. Each VALUES.txt (one finite number per line, e.g. the uncensored ln K of an
//! `analyze --json` run) is fitted as well. Every fit uses the options of
//! `guvsort analyze` (`FitOptions::default()` with `Components::Fixed(3)`), and once more
//! with `max_iter` 100 000 (the converged optimum). Times are the best and the median of
//! 5 runs, in ms. Then the deconvolved fit (`fit_xd`) of the ridge with per-event error
//! variances eᵢ ~ U[0, 0.1] added to the values, and `refine` from the fitted model.

use guvsort::mixture::{fit, fit_xd, refine, Components, FitOptions, FitResult};
use guvsort::rng::Rng;
use std::time::Instant;

fn ridge(n: usize, seed: u64) -> Vec<f64> {
    let mut r = Rng::new(seed);
    (0..n)
        .map(|_| {
            let u = r.uniform();
            if u < 0.04 {
                -2.9 + 0.55 * r.normal()
            } else if u < 0.52 {
                -1.5 + 0.3 * r.normal()
            } else {
                1.0 + 0.6 * r.normal()
            }
        })
        .collect()
}

fn time(name: &str, x: &[f64], opts: &FitOptions) {
    time_with(name, x, opts, |x, o| fit(x, o).expect("fit"));
}

fn time_with(
    name: &str,
    x: &[f64],
    opts: &FitOptions,
    f: impl Fn(&[f64], &FitOptions) -> FitResult,
) {
    let mut ms = Vec::new();
    let mut last = None;
    for _ in 0..5 {
        let t = Instant::now();
        let r = f(x, opts);
        ms.push(t.elapsed().as_secs_f64() * 1e3);
        last = Some(r);
    }
    ms.sort_by(f64::total_cmp);
    let r = last.expect("5 runs");
    println!(
        "{name:<28} n {:>6} max_iter {:>6}: best {:>8.1} ms, median {:>8.1} ms; ll {:.10} n_iter {} converged {}; w {:.4?} m {:.4?} s {:.4?}",
        x.len(),
        opts.max_iter,
        ms[0],
        ms[2],
        r.log_likelihood,
        r.n_iter,
        r.converged,
        r.model.weights(),
        r.model.means(),
        r.model.sds()
    );
}

fn main() -> anyhow::Result<()> {
    let analyze = FitOptions {
        components: Components::Fixed(3),
        ..FitOptions::default()
    };
    let converged = FitOptions {
        max_iter: 100_000,
        ..analyze
    };
    let mut sets: Vec<(String, Vec<f64>)> = vec![
        ("ridge seed 1".into(), ridge(5_000, 1)),
        ("ridge seed 1".into(), ridge(20_000, 1)),
    ];
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.first().map(String::as_str) == Some("--dump") {
        let dir = args
            .get(1)
            .ok_or_else(|| anyhow::anyhow!("--dump needs a directory"))?;
        for (_, x) in &sets {
            let path = format!("{dir}/ridge_{}.txt", x.len());
            std::fs::write(
                &path,
                x.iter().map(|v| format!("{v:?}\n")).collect::<String>(),
            )?;
            println!("{path}: {} values", x.len());
        }
        return Ok(());
    }
    for path in args {
        let x: Vec<f64> = std::fs::read_to_string(&path)?
            .lines()
            .filter(|l| !l.trim().is_empty())
            .map(|l| l.trim().parse())
            .collect::<Result<_, _>>()?;
        sets.push((path, x));
    }
    for (name, x) in &sets {
        time(name, x, &analyze);
        time(name, x, &converged);
    }
    for n in [5_000, 20_000] {
        let mut r = Rng::new(2);
        let e: Vec<f64> = (0..n).map(|_| r.range(0.0, 0.1)).collect();
        let x: Vec<f64> = ridge(n, 1)
            .iter()
            .zip(&e)
            .map(|(v, ei)| v + ei.sqrt() * r.normal())
            .collect();
        time_with("fit_xd ridge + U[0,0.1] err", &x, &analyze, |x, o| {
            fit_xd(x, &e, o).expect("fit_xd")
        });
        let start = fit_xd(&x, &e, &analyze).expect("fit_xd").model;
        time_with("refine xd from its optimum", &x, &analyze, |x, o| {
            refine(x, Some(&e), &start, o).expect("refine")
        });
        time_with("fit (plain) on the same x", &x, &analyze, |x, o| {
            fit(x, o).expect("fit")
        });
    }
    Ok(())
}
