//! `guvsort simulate`: a synthetic measurement with ground truth.

use super::{CliError, CliResult};
use crate::simulate::{self, Scene};
use clap::Args;
use std::path::PathBuf;

#[derive(Debug, Clone, Args)]
#[command(after_help = "\
Scenes (parameters in the module docs of guvsort::simulate):
  dopc        DOPC, K 0.186 N/m, Q 0.04 µL/s, L 20 µm, CellCarrierB 23.7 °C, 6 % outliers
  smchol      SM/Chol 1:1, K 2.5 N/m, Q 0.08 µL/s; many corrected D ≤ 0
  smchol-q04  as smchol at Q 0.04 µL/s
  mixed       DOPC + SM/Chol 1:1 at Q 0.08, η 4.71 mPa·s, 4 % outliers (the paper's 1000 + 1000)
  drift       DOPC-like, K 0.18 N/m stepping to 0.30 N/m at event n/2
  extremes    tiny and huge areas, very stiff vesicles, degenerate contours, ROI-border events

Ground truth is stored as dclab user-defined features: userdef0 true K (N/m),
userdef1 true class (0 outlier, 1 soft/DOPC-like, 2 stiff/SM-Chol-like), userdef2 true D,
userdef3 true area (µm²), userdef4 kind code.

Example:
  guvsort simulate --scene mixed --events 2000 --seed 1 --out mixed.rtdc
  guvsort analyze mixed.rtdc --components 3")]
pub struct SimulateArgs {
    /// Scene name (see below).
    #[arg(long, value_parser = parse_scene)]
    pub scene: Scene,
    /// Number of events.
    #[arg(long, default_value_t = 2000)]
    pub events: usize,
    /// Seed: the same seed gives the same file.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output .rtdc file (overwritten).
    #[arg(long, value_name = "FILE.rtdc")]
    pub out: PathBuf,
    /// Also store the binary masks (events/mask), as Shape-In can.
    #[arg(long)]
    pub masks: bool,
}

fn parse_scene(s: &str) -> Result<Scene, String> {
    s.parse::<Scene>().map_err(|e| e.to_string())
}

pub fn run(a: &SimulateArgs) -> CliResult {
    if a.events == 0 {
        return Err(CliError::bad_input(anyhow::anyhow!(
            "--events must be at least 1"
        )));
    }
    super::check_output("--out", &a.out)?;
    let sim = simulate::simulate(a.scene, a.events, a.seed);
    let n = if a.masks {
        simulate::write_with_masks(&sim, &a.out)
    } else {
        simulate::write(&sim, &a.out)
    }
    .map_err(|e| anyhow::anyhow!("{e}"))?;
    eprintln!(
        "wrote {n} events of scene {} (seed {}) to {}",
        a.scene.name(),
        a.seed,
        a.out.display()
    );
    Ok(())
}
