//! Runs the live-mixture seed study ([`guvsort::study`]) and prints one line per seed
//! and a summary per scene: `cargo run --release --example seed_study -- [SEEDS] [N]
//! [plain|deconvolved] [refit|norefit] [SCENES…]`.

use guvsort::mixture::MixtureKind;
use guvsort::simulate::Scene;
use guvsort::study::{config, run_seed, summarise, StudyScene};

fn main() -> anyhow::Result<()> {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let seeds: u64 = a.first().map_or(Ok(20), |s| s.parse())?;
    let n: usize = a.get(1).map_or(Ok(2000), |s| s.parse())?;
    let model: MixtureKind = a.get(2).map_or(Ok(MixtureKind::Deconvolved), |s| {
        s.parse().map_err(anyhow::Error::msg)
    })?;
    let refit = a.get(3).is_none_or(|s| s != "norefit");
    let scenes: Vec<StudyScene> = if a.len() > 4 {
        a[4..]
            .iter()
            .map(|s| StudyScene::parse(s).map_err(anyhow::Error::msg))
            .collect::<anyhow::Result<_>>()?
    } else {
        vec![
            StudyScene::plain(Scene::Mixed),
            StudyScene::plain(Scene::Dopc),
            StudyScene::plain(Scene::SmChol),
            StudyScene::plain(Scene::Drift),
            StudyScene {
                scene: Scene::Mixed,
                unsteady_fraction: Some(0.10),
            },
        ]
    };
    for sc in scenes {
        let mut runs = Vec::new();
        let list: Vec<u64> = match std::env::var("GUVSORT_STUDY_SEEDS") {
            Ok(v) => v.split(',').filter_map(|x| x.trim().parse().ok()).collect(),
            Err(_) => (0..seeds).collect(),
        };
        for seed in list {
            let mut cfg = config(sc.scene, model, refit);
            // Experiments: GUVSORT_STUDY_ALPHA / _LAMBDA / _N0 override the online step;
            // GUVSORT_STUDY_SEEDS=7,12 runs those seeds; GUVSORT_STUDY_MODELS prints the
            // live and the batch model of each seed.
            let env = |k: &str| std::env::var(k).ok().and_then(|v| v.parse::<f64>().ok());
            if let Some(v) = env("GUVSORT_STUDY_ALPHA") {
                cfg.mixture.online.alpha = v;
            }
            if let Some(v) = env("GUVSORT_STUDY_LAMBDA") {
                cfg.mixture.online.lambda = v;
            }
            if let Some(v) = env("GUVSORT_STUDY_N0") {
                cfg.mixture.online.warmup_events = v;
            }
            if let Some(v) = env("GUVSORT_STUDY_MAXDIS") {
                cfg.refit.max_disagreement = v;
            }
            let r = run_seed(sc, seed, n, cfg)?;
            println!(
                "{} seed {:>2}: err {:>7} changes {} (last at {:?}) refits {} agree {:.4} after {:.4} quarters {:?} K run {:?} batch {:?}",
                r.scene,
                seed,
                r.err_batch.map_or("-".into(), |e| format!("{:.2}%", 100.0 * e)),
                r.changes,
                r.last_change_at,
                r.refits,
                r.agreement.unwrap_or(f64::NAN),
                r.agreement_after_change.unwrap_or(f64::NAN),
                r.agreement_by_quarter.iter().map(|a| a.map(|a| (a * 1000.0).round() / 1000.0)).collect::<Vec<_>>(),
                r.k_running.iter().map(|k| k.map(|k| (k * 1000.0).round() / 1000.0)).collect::<Vec<_>>(),
                r.k_batch.iter().map(|k| k.map(|k| (k * 1000.0).round() / 1000.0)).collect::<Vec<_>>()
            );
            if std::env::var_os("GUVSORT_STUDY_MODELS").is_some() {
                let f = |m: &Option<[Vec<f64>; 3]>| {
                    m.as_ref().map(|m| {
                        m.iter()
                            .map(|v| {
                                v.iter()
                                    .map(|x| format!("{x:.3}"))
                                    .collect::<Vec<_>>()
                                    .join(" ")
                            })
                            .collect::<Vec<_>>()
                            .join(" | ")
                    })
                };
                println!("    live  w | mu | sd: {:?}", f(&r.live_model));
                println!("    batch w | mu | sd: {:?}", f(&r.batch_model));
            }
            runs.push(r);
        }
        println!("SUMMARY {:?}", summarise(&runs));
    }
    Ok(())
}
