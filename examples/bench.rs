//! Runs `guvsort bench` without the CLI wiring (the same library call the `bench`
//! subcommand makes): `cargo run --release --example bench -- --out bench-results`.
//!
//! Flags: `--out DIR` (default `bench-results`), `--quick`, `--json`, `--peers`.

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut opts = guvsort::bench::BenchOptions { out: "bench-results".into(), quick: false, peers: false, command: format!("cargo run --release --example bench -- {}", args.join(" ")) };
    let mut json = false;
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--out" => opts.out = it.next().ok_or_else(|| anyhow::anyhow!("--out needs a directory"))?.into(),
            "--quick" => opts.quick = true,
            "--peers" => opts.peers = true,
            "--json" => json = true,
            other => anyhow::bail!("unknown argument {other:?} (flags: --out DIR, --quick, --json, --peers)"),
        }
    }
    let s = guvsort::bench::run(&opts)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&s)?);
    } else {
        println!("wrote {}/report.md", opts.out.display());
        for t in &s.targets {
            println!("  {}: {} — {}", t.name, t.measured, if t.met { "met" } else { "NOT met" });
        }
    }
    Ok(())
}
