//! The batch K of each class on the first n events of one seed, for growing n: how
//! much the batch estimate itself still moves late in a run, which bounds how close
//! any live sorter's running K can stay to the batch K of all events.
//! `cargo run --release --example prefix_probe -- SEED [mixed|drift]`.
//!
//! Measured on `mixed` seed 12 (deconvolved, 2026-12-17): the soft class's batch K is
//! 0.217, 0.222, 0.216, 0.212 and 0.211 N/m on the first 1500, 1750, 1900, 1950 and
//! 2000 events — 100 events move it by 2.4 %.
use guvsort::analysis;
use guvsort::simulate::{self, Scene};
use guvsort::study::{batch_config, batch_k, config, features, StudyScene};
fn main() -> anyhow::Result<()> {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let seed: u64 = a[0].parse()?;
    let scene = if a.get(1).map(|s| s.as_str()) == Some("drift") {
        Scene::Drift
    } else {
        Scene::Mixed
    };
    let sc = StudyScene::plain(scene);
    let sim = simulate::simulate_with(sc.scene, sc.params(), 2000, seed);
    let (meas, feats) = features(&sim)?;
    let cfg = config(scene, guvsort::mixture::MixtureKind::Deconvolved, true);
    for n in [
        1000, 1250, 1500, 1600, 1700, 1750, 1800, 1850, 1900, 1950, 2000,
    ] {
        let r = analysis::analyze(&feats[..n], &meas, &batch_config(&cfg))
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let m = r.model.as_ref().unwrap();
        println!(
            "n {n}: K {:?} means {:?} w {:?}",
            batch_k(&r)
                .iter()
                .map(|k| k.map(|v| (v * 1000.0).round() / 1000.0))
                .collect::<Vec<_>>(),
            m.means()
                .iter()
                .map(|v| (v * 100.0).round() / 100.0)
                .collect::<Vec<_>>(),
            m.weights()
                .iter()
                .map(|v| (v * 1000.0).round() / 1000.0)
                .collect::<Vec<_>>()
        );
    }
    Ok(())
}
