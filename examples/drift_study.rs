//! The `drift` scene over 20 seeds: how the running K with forgetting follows the step
//! (the numbers quoted in `tests/it/live_drift.rs`). `cargo run --release --example
//! drift_study [φ]`.

use guvsort::mixture::Components;
use guvsort::simulate::{self, Scene};
use guvsort::study::{batch_vesicle_k, drift_config, running_k_trajectory};

fn main() -> anyhow::Result<()> {
    let phi: f64 = std::env::args().nth(1).map_or(Ok(0.995), |s| s.parse())?;
    let (n, step) = (4000, 2000);
    for seed in 1..=20u64 {
        let sim = simulate::simulate(Scene::Drift, n, seed);
        let k = |r| batch_vesicle_k(&sim, r, Components::Fixed(2));
        let (kb, ka) = (
            k(0..step)?.unwrap_or(f64::NAN),
            k(step..n)?.unwrap_or(f64::NAN),
        );
        let t = running_k_trajectory(&sim, drift_config(phi), 10)?;
        let err = |k: f64| (k - ka).abs() / ka;
        let lag = t
            .iter()
            .find(|(i, k)| *i > step && err(*k) < 0.1)
            .map(|(i, _)| i - step);
        let last_bad = t
            .iter()
            .filter(|(i, k)| *i > step && err(*k) >= 0.1)
            .map(|(i, _)| *i)
            .max();
        let good = last_bad.map_or(0, |i| i + 10 - step);
        let tail: Vec<f64> = t
            .iter()
            .filter(|(i, _)| *i > n - 1000)
            .map(|(_, k)| err(*k))
            .collect();
        let track = tail.iter().sum::<f64>() / tail.len().max(1) as f64;
        let end1 = running_k_trajectory(&sim, drift_config(1.0), 10)?
            .last()
            .map_or(f64::NAN, |e| e.1 / ka - 1.0);
        println!(
            "seed {seed:2}: batch K before {kb:.4} after {ka:.4}; φ {phi}: lag {lag:?} \
             tracking error (last 1000) {:.1} % within 10 % for good after {good}; \
             φ = 1 ends {:+.1} %",
            100.0 * track,
            100.0 * end1
        );
    }
    Ok(())
}
