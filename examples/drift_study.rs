//! The `drift` scene over 20 seeds: how the running K with forgetting follows the step
//! (the numbers quoted in `tests/live_drift.rs`). `cargo run --release --example
//! drift_study [φ]`.
use guvsort::analysis::{self, AnalysisConfig, Role};
use guvsort::client;
use guvsort::measurement::{Measurement, Overrides};
use guvsort::mixture::Components;
use guvsort::service::{Sorter, SorterConfig};
use guvsort::simulate::{self, Scene, SimMeasurement};
use guvsort_proto::{class_flags, ContourEvent};

fn traj(sim: &SimMeasurement, phi: f64) -> Vec<(usize, f64)> {
    let mut cfg = SorterConfig {
        instrument: "drift".into(),
        ..SorterConfig::default()
    };
    cfg.mixture.components = Components::Fixed(2);
    cfg.warmup.events = 500;
    cfg.warmup.background = false;
    cfg.refit.background = false;
    cfg.policy.deadline_us = 0;
    cfg.population.forgetting = phi;
    let mut s = Sorter::new(cfg, None).unwrap();
    s.on_measurement(
        &client::measurement_info(1, &sim.meta, "drift"),
        &Overrides::default(),
    )
    .unwrap();
    let mut ev = Box::new(ContourEvent::new(1, 0, 0, 0));
    let mut out = vec![];
    for (i, e) in sim.events.iter().enumerate() {
        ev.event_index = i as u64;
        ev.frame = e.frame;
        ev.timestamp_ns = i as u64 + 1;
        client::fill_event(&mut ev, &e.contour);
        let (_, learn) = s.decide(&ev, 0);
        s.learn(learn).unwrap();
        if s.warmed_up() && (i + 1) % 10 == 0 {
            let r = s.report();
            let c = &r.classes()[1];
            if c.flags & class_flags::NO_K_RUNNING == 0 {
                out.push((i + 1, c.k_running));
            }
        }
    }
    out
}
fn batch_k(sim: &SimMeasurement, range: std::ops::Range<usize>) -> f64 {
    let contours: Vec<_> = sim.events[range]
        .iter()
        .map(|e| e.contour.clone())
        .collect();
    let meas = Measurement::resolve(&sim.meta, &Overrides::default()).unwrap();
    let a = analysis::analyze(
        &client::features_of(&contours, meas.pixel_size_um),
        &meas,
        &AnalysisConfig {
            components: Components::Fixed(2),
            ..AnalysisConfig::default()
        },
    )
    .unwrap();
    a.populations
        .iter()
        .rev()
        .find(|p| p.role == Role::Vesicle)
        .unwrap()
        .k_collective
        .unwrap()
}
fn main() {
    let phi: f64 = std::env::args()
        .nth(1)
        .map(|s| s.parse().unwrap())
        .unwrap_or(0.995);
    for seed in 1..=20u64 {
        let sim = simulate::simulate(Scene::Drift, 4000, seed);
        let kb = batch_k(&sim, 0..2000);
        let ka = batch_k(&sim, 2000..4000);
        let t = traj(&sim, phi);
        let err = |k: f64, r: f64| (k - r).abs() / r;
        let lag = t
            .iter()
            .find(|(i, k)| *i > 2000 && err(*k, ka) < 0.1)
            .map(|(i, _)| i - 2000);
        let last_bad = t
            .iter()
            .filter(|(i, k)| *i > 2000 && err(*k, ka) >= 0.1)
            .map(|(i, _)| *i)
            .max();
        let good = last_bad.map(|i| i + 10 - 2000).unwrap_or(0);
        let tail: Vec<f64> = t
            .iter()
            .filter(|(i, _)| *i > 3000)
            .map(|(_, k)| err(*k, ka))
            .collect();
        let track = tail.iter().sum::<f64>() / tail.len() as f64;
        let end1 = traj(&sim, 1.0).last().unwrap().1 / ka - 1.0;
        println!("seed {seed:2}: batch K before {kb:.4} after {ka:.4}; φ {phi}: lag {lag:?} tracking error (last 1000) {:.1} % within 10 % for good after {good}; φ = 1 ends {:+.1} %", 100.0 * track, 100.0 * end1);
    }
}
