//! `guvsort demo`: the whole sort path on this machine, on a simulated measurement.
//!
//! A `mixed` scene (DOPC + SM/Chol, the paper's 1000 + 1000, with outliers) is built in
//! memory; three threads — replay (the acquisition side), serve (the sorter) and gate
//! (the sort-gate driver) — talk over iceoryx2 services under a private prefix; then the
//! batch analysis of the same events is run and compared with what the live sorter did.

use super::{CliError, CliResult};
use crate::analysis::{self, AnalysisConfig};
use crate::client::{self, ClientTransport, Rate, ReplayOptions};
use crate::gate::quality::{sort_quality, SortQuality};
use crate::gate::{Counts, GateSection, Mode};
use crate::measurement::{Measurement, Overrides};
use crate::mixture::Components;
use crate::service::config::{SorterConfig, TransportKind, WaitMode};
use crate::service::harness::{self, InProcess};
use crate::simulate::{self, Scene};
use clap::Args;
use guvsort_proto::ReasonCode;
use std::time::Duration;

#[derive(Debug, Clone, Args)]
#[command(after_help = "\
What it prints: decisions by reason, the running K per class against the batch
(`analyze`) result on the same events, the fraction of post-warm-up events the live
sorter put in the same class as the batch analysis, the send → decision latency, and the
gate's side: each SORT decision's pulse timed to the vesicle's arrival at an actuator
--actuator-distance-um downstream (fired, late, aborted by the --gate-mode coincidence
rule), and the purity and yield of the sorted fraction against the scene's truth (the
stiff vesicles). Absolute latencies are this machine's; compare them with `bench`.")]
pub struct DemoArgs {
    /// Events of the simulated `mixed` scene.
    #[arg(long, default_value_t = 2000)]
    pub events: usize,
    /// Seed of the scene.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Replay rate, events/s (the instrument's ~1000–4000), or `max`.
    #[arg(long, default_value = "4000")]
    pub rate: String,
    /// Warm-up events of the live mixture.
    #[arg(long, default_value_t = 500)]
    pub warmup: usize,
    /// Distance from the imaging region to the sort actuator, µm: the gate times each
    /// pulse to the vesicle's arrival there (the scene's flow rate and channel give
    /// its speed).
    #[arg(long, default_value_t = 1000.0)]
    pub actuator_distance_um: f64,
    /// The gate's coincidence rule: purity, yield or single.
    #[arg(long, default_value = "purity", value_parser = parse_mode)]
    pub gate_mode: Mode,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

fn parse_mode(s: &str) -> Result<Mode, String> {
    match s {
        "purity" => Ok(Mode::Purity),
        "yield" => Ok(Mode::Yield),
        "single" => Ok(Mode::Single),
        _ => Err(format!("{s:?}: purity, yield or single")),
    }
}

/// The gate's side of the demo: what became of the SORT decisions, and the purity and
/// yield of the sorted fraction against the scene's truth (target: the stiff class).
#[derive(Debug, Clone, serde::Serialize)]
pub struct DemoGate {
    pub mode: &'static str,
    /// How the transit delay was worked out.
    pub delay: String,
    pub counts: Counts,
    pub quality: SortQuality,
    /// Fire time − read time of the SORT decisions, µs.
    pub margin_us: serde_json::Value,
}

/// The demo's result.
#[derive(Debug, Clone, serde::Serialize)]
pub struct DemoResult {
    pub events_in: u64,
    pub decisions: u64,
    pub drops: u64,
    pub decisions_by_reason: std::collections::BTreeMap<String, u64>,
    pub gate_triggers: u64,
    pub gate: DemoGate,
    /// Post-warm-up events (classified live and by the batch) in the same class;
    /// `null` when no event was classified live (the warm-up did not end: e.g. most
    /// events were lost because the sorter could not keep up with `--rate`).
    pub agreement_with_batch: Option<f64>,
    pub agreement_events: u64,
    pub latency_us: serde_json::Value,
    pub decision_age_at_gate_us: serde_json::Value,
    pub rate_hz: f64,
    pub classes: Vec<DemoClass>,
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct DemoClass {
    pub class: usize,
    pub role: String,
    pub n_live: u64,
    pub k_running: Option<f64>,
    pub k_running_ci: [Option<f64>; 2],
    pub k_batch: Option<f64>,
    pub k_truth: Option<f64>,
}

pub fn run(a: &DemoArgs) -> CliResult {
    let r = demo(a)?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
        return Ok(());
    }
    println!("guvsort demo: simulated `mixed` scene ({} events, seed {}), replay → serve → gate over iceoryx2", a.events, a.seed);
    println!(
        "  events in {}, decisions {}, drops {}, gate triggers {} (rate {:.0} events/s)",
        r.events_in, r.decisions, r.drops, r.gate_triggers, r.rate_hz
    );
    println!(
        "  decisions by reason: {}",
        r.decisions_by_reason
            .iter()
            .map(|(k, v)| format!("{k} {v}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let g = &r.gate;
    let pct = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{:.1} %", 100.0 * x));
    println!(
        "  gate ({} mode, {}): fired {}, late {}, aborted {}, dropped {}",
        g.mode, g.delay, g.counts.fired, g.counts.late, g.counts.aborted, g.counts.dropped
    );
    println!(
        "  sorted fraction against the truth (stiff vesicles): purity {} of {} events, yield {} of {} stiff vesicles",
        pct(g.quality.purity),
        g.quality.sorted,
        pct(g.quality.yield_),
        g.quality.true_targets
    );
    match r.agreement_with_batch {
        Some(a) => println!("  agreement with the batch analysis after warm-up: {:.2} % of {} events", 100.0 * a, r.agreement_events),
        None => println!("  agreement with the batch analysis: no event was classified live (warm-up not over; {} drops — try --rate max)", r.drops),
    }
    println!();
    println!("  class role      n live   running K [95 % CI] (N/m)      batch K   truth");
    for c in &r.classes {
        let f = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{x:.3}"));
        println!(
            "  {:>5} {:<8} {:>7}   {:>7} [{}, {}]   {:>14} {:>7}",
            c.class,
            c.role,
            c.n_live,
            f(c.k_running),
            f(c.k_running_ci[0]),
            f(c.k_running_ci[1]),
            f(c.k_batch),
            f(c.k_truth)
        );
    }
    if let Some(l) = r.latency_us.as_object() {
        println!();
        println!(
            "  send → decision latency (µs): p50 {} p99 {} p99.9 {} max {}",
            l["p50"], l["p99"], l["p999"], l["max"]
        );
    }
    Ok(())
}

/// Runs the demo and returns its numbers.
///
/// # Errors
/// A transport that cannot be set up, or a failed analysis.
pub fn demo(a: &DemoArgs) -> Result<DemoResult, CliError> {
    let rate = match a.rate.as_str() {
        "max" => Rate::Max { window: 64 },
        s => Rate::Hz(s.parse::<f64>().ok().filter(|r| *r > 0.0).ok_or_else(|| {
            CliError::bad_input(anyhow::anyhow!("--rate {s:?}: events per second or `max`"))
        })?),
    };
    if a.events < a.warmup + 10 {
        return Err(CliError::bad_input(anyhow::anyhow!(
            "--events {} must exceed --warmup {} by at least 10",
            a.events,
            a.warmup
        )));
    }
    let sim = simulate::simulate(Scene::Mixed, a.events, a.seed);
    let contours: Vec<_> = sim.events.iter().map(|e| e.contour.clone()).collect();
    let prefix = format!("guvsort-demo/p{}", std::process::id());
    let instrument = "demo";
    let mut cfg = SorterConfig {
        instrument: instrument.into(),
        ..SorterConfig::default()
    };
    cfg.transport.service_prefix = prefix.clone();
    cfg.transport.input = TransportKind::Iceoryx2;
    // Event-driven, not busy-polling: on two cores the replayer's paced spin and a
    // busy sorter left the background warm-up fit no core, and at 4000 events/s the
    // 2000-event run ended before the warm-up did.
    cfg.transport.wait = WaitMode::Event;
    cfg.transport.decisions = vec![TransportKind::Iceoryx2];
    cfg.transport.reports = vec![];
    cfg.mixture.components = Components::Fixed(3);
    cfg.warmup.events = a.warmup;
    if matches!(rate, Rate::Max { .. }) {
        // Flow-controlled: the replayer waits for decisions, so waiting for a warm-up
        // fit that outlasts another warm-up's worth of events loses nothing (a slow
        // machine would otherwise decide WARMUP for the whole run). A paced feed
        // never waits: the events service would lose what arrives meanwhile.
        cfg.warmup.wait_after = a.warmup;
    }
    cfg.policy.deadline_us = 0;
    cfg.validate().map_err(|e| {
        CliError::bad_input(anyhow::anyhow!(
            "--warmup {}: the live sorter refuses it: {e}",
            a.warmup
        ))
    })?;
    let info = client::measurement_info(1, &sim.meta, instrument);
    let gate_cfg = GateSection {
        mode: a.gate_mode,
        distance_um: Some(a.actuator_distance_um),
        flow_rate_ul_s: sim.meta.flow_rate_ul_s,
        channel_width_um: sim.meta.channel_width_um.unwrap_or(20.0),
        poll_us: 200.0,
        ..GateSection::default()
    };
    let (_, delay) = gate_cfg.delay().map_err(CliError::bad_input)?;
    let timing = gate_cfg.timing().map_err(CliError::bad_input)?;
    let run = harness::run(
        &cfg,
        &contours,
        &info,
        &InProcess {
            client: ClientTransport::Iceoryx2,
            replay: ReplayOptions {
                rate,
                loops: 1,
                measurement_id: 1,
                drain_timeout: Duration::from_secs(20),
            },
            gate_idle_timeout: Duration::from_secs(10),
            gate: gate_cfg.clone(),
            connect_timeout: Duration::from_secs(20),
            settle: Duration::ZERO,
        },
    )
    .map_err(|e| anyhow::anyhow!(e))?;
    let (st, summary, gate_stats) = (run.replay, run.summary, run.gate);

    // The batch analysis of the same events.
    let meas =
        Measurement::resolve(&sim.meta, &Overrides::default()).map_err(CliError::bad_input)?;
    let acfg = AnalysisConfig {
        components: Components::Fixed(3),
        ..AnalysisConfig::default()
    };
    let batch = analysis::analyze(
        &analysis::measure(contours.iter().map(Vec::as_slice), meas.pixel_size_um),
        &meas,
        &acfg,
    )
    .map_err(|e| anyhow::anyhow!(e))?;
    let (mut agree, mut total) = (0u64, 0u64);
    for (i, d) in st.per_event.iter().enumerate() {
        let (Some(d), Some(bc)) = (d, batch.per_event[i].class) else {
            continue;
        };
        if d.class < 0 || d.reason == ReasonCode::WARMUP.code() {
            continue;
        }
        total += 1;
        if d.class as usize == bc {
            agree += 1;
        }
    }
    let rep = &summary.final_report;
    let truth = [None, Some(sim.params.k_soft), Some(sim.params.k_stiff)];
    let classes = rep
        .classes()
        .iter()
        .enumerate()
        .map(|(i, c)| DemoClass {
            class: i,
            role: batch
                .populations
                .get(i)
                .map_or("vesicle".into(), |p| format!("{:?}", p.role).to_lowercase()),
            n_live: c.n,
            k_running: c.running_k(),
            k_running_ci: [c.running_k().and(c.ci_lo()), c.running_k().and(c.ci_hi())],
            k_batch: batch.populations.get(i).and_then(|p| p.k_collective),
            k_truth: truth.get(i).copied().flatten(),
        })
        .collect();
    let counters = &summary.counters;
    let stiff = |_: u32, i: u64| {
        sim.events
            .get(i as usize)
            .is_some_and(|e| e.true_class == 2)
    };
    let true_targets = sim.events.iter().filter(|e| e.true_class == 2).count() as u64;
    let quality = sort_quality(&gate_stats.outcomes, timing.window_ns, &stiff, true_targets);
    let m = &gate_stats.margin_ns;
    let q = |x: f64| m.quantile(x).map(|v| v as f64 / 1e3);
    let gate = DemoGate {
        mode: a.gate_mode.name(),
        delay,
        counts: gate_stats.counts,
        quality,
        margin_us: serde_json::json!({
            "p50": q(0.5), "p99": q(0.01), "p99_9": q(0.001), "min": m.min().map(|v| v as f64 / 1e3),
        }),
    };
    Ok(DemoResult {
        events_in: counters.events_in,
        decisions: counters.decided(),
        drops: counters.dropped(),
        decisions_by_reason: client::reason_counts(&counters.decisions)
            .into_iter()
            .map(|(k, v)| (k.to_string(), v))
            .collect(),
        gate_triggers: gate_stats.triggers(),
        gate,
        agreement_with_batch: (total > 0).then(|| agree as f64 / total as f64),
        agreement_events: total,
        latency_us: super::live::percentiles(&st.latency_us),
        decision_age_at_gate_us: super::live::percentiles(&gate_stats.age_us),
        rate_hz: st.rate(),
        classes,
    })
}
