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
            .map(|s| {
                if s == "mixed10" {
                    StudyScene {
                        scene: Scene::Mixed,
                        unsteady_fraction: Some(0.10),
                    }
                } else {
                    StudyScene::plain(s.parse().unwrap())
                }
            })
            .collect()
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
        for seed in 0..seeds {
            let r = run_seed(sc, seed, n, config(sc.scene, model, refit))?;
            println!(
                "{} seed {:>2}: err {:>7} changes {} (last at {:?}) refits {} agree {:.4} after {:.4} K run {:?} batch {:?}",
                r.scene,
                seed,
                r.err_batch.map_or("-".into(), |e| format!("{:.2}%", 100.0 * e)),
                r.changes,
                r.last_change_at,
                r.refits,
                r.agreement.unwrap_or(f64::NAN),
                r.agreement_after_change.unwrap_or(f64::NAN),
                r.k_running.iter().map(|k| k.map(|k| (k * 1000.0).round() / 1000.0)).collect::<Vec<_>>(),
                r.k_batch.iter().map(|k| k.map(|k| (k * 1000.0).round() / 1000.0)).collect::<Vec<_>>()
            );
            runs.push(r);
        }
        println!("SUMMARY {:?}", summarise(&runs));
    }
    Ok(())
}
