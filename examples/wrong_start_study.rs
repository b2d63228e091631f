//! A sorter started from the wrong model of issue 10 (two components in the soft
//! population, outliers unmodelled) over seeds of `mixed`: changes, where, and the
//! running K against the batch. `cargo run --release --example wrong_start_study --
//! [SEEDS] [N] [plain|deconvolved]`.
use guvsort::mixture::{Gmm, MixtureKind};
use guvsort::simulate::Scene;
use guvsort::study::{self, StudyScene};

fn main() -> anyhow::Result<()> {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let seeds: u64 = a.first().map_or(Ok(20), |s| s.parse())?;
    let n: usize = a.get(1).map_or(Ok(2000), |s| s.parse())?;
    let model: MixtureKind = a.get(2).map_or(Ok(MixtureKind::Deconvolved), |s| {
        s.parse().map_err(anyhow::Error::msg)
    })?;
    let wrong = Gmm::new(
        vec![0.25, 0.25, 0.5],
        vec![-1.95, -1.45, 0.9],
        vec![0.2, 0.2, 0.3],
    )?;
    let (mut one_change, mut within) = (0, 0);
    for seed in 0..seeds {
        let cfg = study::config(Scene::Mixed, model, true);
        let r = study::run_seed_from(
            StudyScene::plain(Scene::Mixed),
            seed,
            n,
            cfg,
            Some(wrong.clone()),
        )?;
        let e = r.err_batch.unwrap_or(f64::INFINITY);
        one_change += usize::from(r.changes == 1 && r.last_change_at.is_some_and(|c| c <= 1000));
        within += usize::from(e <= 0.02);
        println!(
            "seed {seed:>2}: changes {} (first {:?}, last {:?}) err {:.2} % agree after {:?} reanchors {}",
            r.changes, r.first_change_at, r.last_change_at, 100.0 * e, r.agreement_after_change, r.reanchors
        );
    }
    println!("SUMMARY {}: one change within 1000 events {one_change}/{seeds}, K within 2 % {within}/{seeds}", model.name());
    Ok(())
}
