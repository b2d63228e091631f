//! Writes a synthetic scene as an `.rtdc` file (see `guvsort::simulate`).
//!
//! `cargo run --example simulate_scene -- SCENE N SEED OUT.rtdc [--masks]`

use guvsort::simulate::{self, Scene};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 4 || args.iter().any(|a| a == "--help" || a == "-h") {
        eprintln!(
            "usage: simulate_scene SCENE N SEED OUT.rtdc [--masks]\n\nscenes:\n{}",
            Scene::help()
        );
        std::process::exit(2);
    }
    let scene: Scene = args[0].parse()?;
    let n: usize = args[1].parse()?;
    let seed: u64 = args[2].parse()?;
    let sim = simulate::simulate(scene, n, seed);
    let written = if args.iter().any(|a| a == "--masks") {
        simulate::write_with_masks(&sim, &args[3])?
    } else {
        simulate::write(&sim, &args[3])?
    };
    println!(
        "{}: {written} events of scene {scene} (seed {seed}), eta {:.4} mPa s",
        args[3], sim.viscosity_mpa_s
    );
    Ok(())
}
