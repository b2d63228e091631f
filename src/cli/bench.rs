//! `guvsort bench`: the command-line face of [`crate::bench`] — argument parsing and
//! printing only; what is measured and how is documented there.

use crate::bench::{self, BenchOptions};
use clap::Args;
use std::path::PathBuf;

#[derive(Debug, Clone, Args)]
#[command(after_help = "\
Writes DIR/report.md (tables: machine, targets, per-event compute, end-to-end latency
against the bare transport, throughput, error of the running K against run time with
both mixture models and the bootstrap floor of the batch K, the running K over 20 seeds
of every scene, zenoh trimmed vs full payloads, load at 100x, a callgrind profile),
DIR/report.json and SVG plots. Absolute numbers are the machine's;
compare the service/bare ratios measured in the same run.")]
pub struct BenchArgs {
    /// Directory of the report and plots.
    #[arg(long, default_value = "bench-results")]
    pub out: PathBuf,
    /// Smoke run (< 2 minutes in a debug build): fewer events, one paced rate, no profile.
    #[arg(long)]
    pub quick: bool,
    /// Print the measured numbers as one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Also measure dclab / dcnum / scikit-learn side by side (scripts/peers/run_peers.sh;
    /// makes its own Python venv). With GUVSORT_BASELINE_BIN=PATH (and
    /// GUVSORT_BASELINE_LABEL=NAME) an earlier guvsort build's `analyze` of the
    /// 20 000-event file is timed in turn with this one's: before and after.
    #[arg(long)]
    pub peers: bool,
}

/// Runs the benchmark.
///
/// # Errors
/// A transport that cannot be set up, a failed analysis, or an unwritable directory.
pub fn run(a: &BenchArgs) -> Result<(), anyhow::Error> {
    let command = std::env::args().collect::<Vec<_>>().join(" ");
    let s = bench::run(&BenchOptions {
        out: a.out.clone(),
        quick: a.quick,
        peers: a.peers,
        command,
    })?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&s)?);
        return Ok(());
    }
    println!("guvsort bench: wrote {}", a.out.join("report.md").display());
    for t in &s.targets {
        println!(
            "  {:<40} {:<50} {}",
            t.name,
            t.measured,
            if t.met { "met" } else { "NOT met" }
        );
    }
    Ok(())
}
