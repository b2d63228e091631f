//! Model changes on stationary streams, over seeds: each seed's scene (N events)
//! cycled to M events through decide + learn with in-line refits, for a reservoir
//! size; prints the changes and, for each, the gain and the event.
//! `cargo run --release --example stationary_study -- [SEEDS] [M] [RESERVOIR] [SCENE]`.
use guvsort::measurement::Overrides;
use guvsort::mixture::MixtureKind;
use guvsort::service::Sorter;
use guvsort::simulate::{simulate, Scene};
use guvsort::study;
use guvsort::wire::{fill_event, measurement_info};
use guvsort_proto::ContourEvent;

fn main() -> anyhow::Result<()> {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let seeds: u64 = a.first().map_or(Ok(20), |s| s.parse())?;
    let m: usize = a.get(1).map_or(Ok(100_000), |s| s.parse())?;
    let reservoir: usize = a.get(2).map_or(Ok(1000), |s| s.parse())?;
    let scene: Scene = a
        .get(3)
        .map_or(Ok(Scene::Dopc), |s| s.parse().map_err(anyhow::Error::msg))?;
    let mut with_change = 0;
    for seed in 0..seeds {
        let sim = simulate(scene, 5000, 21 + seed);
        let mut cfg = study::config(scene, MixtureKind::Deconvolved, true);
        cfg.refit.reservoir = reservoir;
        let mut s = Sorter::new(cfg, None).map_err(|e| anyhow::anyhow!("{e}"))?;
        s.on_measurement(
            &measurement_info(1, &sim.meta, "study"),
            &Overrides::default(),
        )
        .map_err(|e| anyhow::anyhow!("{e}"))?;
        let mut ev = Box::new(ContourEvent::new(1, 0, 0, 0));
        let mut seen = 0;
        for i in 0..m {
            fill_event(&mut ev, &sim.events[i % sim.events.len()].contour);
            ev.event_index = i as u64;
            let (_, l) = s.decide(&ev, 0);
            s.learn(l).map_err(|e| anyhow::anyhow!("{e}"))?;
            if s.model_changes() > seen {
                seen = s.model_changes();
                let c = s.last_model_change().unwrap();
                println!(
                    "seed {seed}: change at {} gain {:.3} old means {:.2?} w {:.3?} new means {:.2?} w {:.3?}",
                    c.at_event, c.ll_gain_nats, &c.old_mean[..c.old_n as usize], &c.old_weight[..c.old_n as usize],
                    &c.new_mean[..c.new_n as usize], &c.new_weight[..c.new_n as usize]
                );
            }
        }
        with_change += usize::from(seen > 0);
        println!(
            "seed {seed}: changes {seen} refits {} reanchors {}",
            s.refits().0,
            s.reanchors()
        );
    }
    println!("SUMMARY {scene} reservoir {reservoir}: {with_change}/{seeds} seeds with a change");
    Ok(())
}
