//! How well can any live classifier agree with the batch's classes? An oracle that
//! classifies events [t, t+step) with the batch fit of the first t+step events (a
//! little future knowledge; every other live method knows less), against the batch
//! of all events: `cargo run --release --example oracle_agreement -- [SEEDS] [N]
//! [STEP] [SCENES…]`.
//!
//! Measured (2000 events, step 100, deconvolved, 20 seeds; 2026-12-16): the oracle's
//! agreement with the batch of all events over events 500–2000 is below 99 % on 3 of
//! 20 seeds of `mixed` (lowest 0.977, seed 7), 4 of `drift` (0.985) and 3 of `mixed`
//! with 10 % outliers (0.975). The class boundary of a model fit on 600–1900 events is
//! not that of the fit on 2000: events near it change class with the evidence, so a
//! live classifier cannot be held to ≥ 99 % agreement with the final batch on every
//! seed. The live sorter (`examples/seed_study.rs`, same seeds) is on average 0.2–0.3
//! points below this oracle.

use guvsort::analysis;
use guvsort::mixture::MixtureKind;
use guvsort::simulate::{self, Scene};
use guvsort::study::{batch_config, config, features, StudyScene};

fn main() -> anyhow::Result<()> {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let seeds: u64 = a.first().map_or(Ok(20), |s| s.parse())?;
    let n: usize = a.get(1).map_or(Ok(2000), |s| s.parse())?;
    let step: usize = a.get(2).map_or(Ok(100), |s| s.parse())?;
    let scenes: Vec<StudyScene> = if a.len() > 3 {
        a[3..]
            .iter()
            .map(|s| StudyScene::parse(s).map_err(anyhow::Error::msg))
            .collect::<anyhow::Result<_>>()?
    } else {
        vec![StudyScene::plain(Scene::Mixed)]
    };
    let warm = 500;
    for sc in scenes {
        let mut worst = 1.0f64;
        for seed in 0..seeds {
            let cfg = config(sc.scene, MixtureKind::Deconvolved, true);
            let sim = simulate::simulate_with(sc.scene, sc.params(), n, seed);
            let (meas, feats) = features(&sim)?;
            let bc = batch_config(&cfg);
            let full = analysis::analyze(&feats, &meas, &bc)?;
            let (mut agree, mut total) = (0u64, 0u64);
            let mut t = warm;
            while t < n {
                let end = (t + step).min(n);
                let pre = analysis::analyze(&feats[..end], &meas, &bc)?;
                if pre.populations.len() == full.populations.len() {
                    for j in t..end {
                        if let (Some(a), Some(b)) = (
                            pre.per_event.get(j).and_then(|r| r.class),
                            full.per_event.get(j).and_then(|r| r.class),
                        ) {
                            total += 1;
                            agree += u64::from(a == b);
                        }
                    }
                }
                t = end;
            }
            let ag = agree as f64 / total.max(1) as f64;
            worst = worst.min(ag);
            println!(
                "{} seed {seed:>2}: oracle agreement {ag:.4} over {total}",
                sc.label()
            );
        }
        println!("WORST {} {worst:.4}", sc.label());
    }
    Ok(())
}
