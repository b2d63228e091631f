//! The gate's section of the bench report (issue 14): the purity and yield of the
//! sorted fraction against the event rate for each coincidence mode (the sorter's
//! decisions on a `mixed` scene, Poisson arrivals on a simulated clock: deterministic,
//! no machine noise), and the fire jitter and late share measured over iceoryx2 with
//! serve and a paced replay, for each wait setting, with and without `[realtime]`.

use crate::study::prior_model;
use anyhow::{anyhow, Result};
use guvsort_core::measurement::Overrides;
use guvsort_core::mixture::Components;
use guvsort_io::simulate::{self, Scene};
use guvsort_proto::{ContourEvent, SortDecision};
use guvsort_service::client::{fill_event, measurement_info, ClientTransport, Rate, ReplayOptions};
use guvsort_service::config::{RealtimeSection, SorterConfig, TransportKind, WaitMode};
use guvsort_service::gate::quality::{simulate_gate, sort_quality, Arrivals};
use guvsort_service::gate::{GateSection, Mode, WaitSetting};
use guvsort_service::harness::{self, InProcess};
use guvsort_service::Sorter;
use serde::Serialize;
use std::fmt::Write as _;
use std::time::Duration;

/// The modes, in report order.
pub const MODES: [Mode; 3] = [Mode::Purity, Mode::Yield, Mode::Single];

/// Acquisition → decision at the gate in the purity/yield simulation, µs.
pub const SIM_LATENCY_US: u64 = 200;

/// Pulse width = window in the purity/yield simulation, µs.
pub const SIM_WINDOW_US: f64 = 100.0;

/// Purity and yield of one mode at one rate.
#[derive(Debug, Clone, Serialize)]
pub struct QualityPoint {
    pub mode: &'static str,
    pub rate_hz: f64,
    pub purity: Option<f64>,
    pub yield_: Option<f64>,
    pub pulses: u64,
    pub aborted: u64,
    pub sorted: u64,
    pub true_targets: u64,
}

/// Fire jitter and late share of one live run.
#[derive(Debug, Clone, Serialize)]
pub struct JitterRow {
    pub rate_hz: f64,
    pub wait: &'static str,
    /// `[realtime]` on: serve pinned to CPU 1 with SCHED_FIFO 10, the replayer and the
    /// gate on CPU 0.
    pub realtime: bool,
    /// What the system granted, when asked.
    pub realtime_line: String,
    pub events: u64,
    pub fired: u64,
    pub late: u64,
    /// Fired − target, µs: p50, p99, p99.9, max.
    pub jitter_us: [f64; 4],
    /// Fire − read of the SORT decisions at the run's delay, µs: p50 and min.
    pub margin_us: [f64; 2],
    /// (delay µs, share of SORT decisions that would be late at that delay).
    pub late_share: Vec<(f64, f64)>,
    /// The same run's end-to-end latency (the replayer's send → decision received),
    /// µs: p50, p99, p99.9, max; and decisions received of events sent.
    pub e2e_us: [f64; 4],
    pub e2e_decisions: u64,
    pub e2e_sent: u64,
}

/// The gate section.
#[derive(Debug, Clone, Serialize)]
pub struct GateBench {
    pub scene_events: usize,
    pub quality: Vec<QualityPoint>,
    pub jitter: Vec<JitterRow>,
    /// Delay of the live runs, µs.
    pub run_delay_us: f64,
}

/// The sorter's decisions on a `mixed` scene of `n` events (prior from another seed,
/// so classes from the first event), with each event's truth (stiff = target).
fn decided_scene(n: usize) -> Result<(Vec<SortDecision>, Vec<bool>)> {
    let scene = Scene::Mixed;
    let mut cfg = SorterConfig {
        instrument: "bench-gate".into(),
        ..SorterConfig::default()
    };
    cfg.mixture.components = Components::Fixed(3);
    cfg.policy.deadline_us = 0;
    cfg.refit.background = false;
    let prior = prior_model(&simulate::simulate(scene, 2000, 1031), &cfg)?;
    let sim = simulate::simulate(scene, n, 31);
    let mut s = Sorter::new(cfg, Some(prior))?;
    s.on_measurement(
        &measurement_info(1, &sim.meta, "bench-gate"),
        &Overrides::default(),
    )?;
    let mut ev = Box::new(ContourEvent::new(1, 0, 0, 0));
    let mut out = Vec::with_capacity(n);
    for (i, e) in sim.events.iter().enumerate() {
        fill_event(&mut ev, &e.contour);
        ev.event_index = i as u64;
        let (d, l) = s.decide(&ev, 0);
        s.learn(l)?;
        out.push(d);
    }
    let truth = sim.events.iter().map(|e| e.true_class == 2).collect();
    Ok((out, truth))
}

/// Purity and yield against the rate, every mode.
pub fn quality_curve(quick: bool) -> Result<(usize, Vec<QualityPoint>)> {
    let n = if quick { 2000 } else { 20_000 };
    let (decisions, truth) = decided_scene(n)?;
    let targets = truth.iter().filter(|t| **t).count() as u64;
    let rates: &[f64] = if quick {
        &[1000.0, 4000.0]
    } else {
        &[250.0, 500.0, 1000.0, 2000.0, 3000.0, 4000.0]
    };
    let mut pts = Vec::new();
    for &mode in &MODES {
        for &rate in rates {
            let g = GateSection {
                mode,
                delay_us: Some(2000.0),
                pulse_us: SIM_WINDOW_US,
                window_us: Some(SIM_WINDOW_US),
                ..GateSection::default()
            };
            let st = simulate_gate(
                &decisions,
                &Arrivals {
                    rate_hz: rate,
                    latency_ns: SIM_LATENCY_US * 1000,
                    seed: 7,
                },
                &g,
            )?;
            let q = sort_quality(
                &st.outcomes,
                (SIM_WINDOW_US * 1e3) as u64,
                &|_, i| truth.get(i as usize).copied().unwrap_or(false),
                targets,
            );
            pts.push(QualityPoint {
                mode: mode.name(),
                rate_hz: rate,
                purity: q.purity,
                yield_: q.yield_,
                pulses: q.pulses,
                aborted: st.counts.aborted,
                sorted: q.sorted,
                true_targets: targets,
            });
        }
    }
    Ok((n, pts))
}

/// One live run: serve + gate + paced replay over iceoryx2.
fn live_run(
    rate: f64,
    n: usize,
    wait: WaitSetting,
    realtime: bool,
    delay_us: f64,
    tag: &str,
) -> Result<JitterRow> {
    let sim = simulate::simulate(Scene::Mixed, n, 41);
    let contours: Vec<_> = sim.events.iter().map(|e| e.contour.clone()).collect();
    let mut cfg = SorterConfig {
        instrument: "gate".into(),
        ..SorterConfig::default()
    };
    cfg.transport.service_prefix = format!("guvsort-bench/p{}-{tag}", std::process::id());
    cfg.transport.input = TransportKind::Iceoryx2;
    cfg.transport.wait = WaitMode::Event;
    cfg.transport.decisions = vec![TransportKind::Iceoryx2];
    cfg.transport.reports = vec![];
    cfg.mixture.components = Components::Fixed(3);
    cfg.policy.deadline_us = 0;
    cfg.refit.nice = crate::bench::BENCH_REFIT_NICE;
    let mut replayer_rt = None;
    // The CPUs this thread had, to give back after a realtime run (a thread pinned to
    // one CPU sees `available_parallelism` = 1, so it cannot be asked afterwards; the
    // processes the bench starts later, the peers section's, inherit the mask).
    let cpus_before = realtime.then(guvsort_service::realtime::allowed_cpus);
    if realtime {
        cfg.realtime = RealtimeSection {
            cpus: vec![1],
            fifo_priority: 10,
            mlock: false,
        };
        // This thread replays (and starts the gate's): CPU 0.
        replayer_rt = Some(guvsort_service::realtime::apply(&RealtimeSection {
            cpus: vec![0],
            ..RealtimeSection::default()
        }));
    }
    let gate = GateSection {
        mode: Mode::Yield,
        delay_us: Some(delay_us),
        wait,
        ..GateSection::default()
    };
    let run = harness::run(
        &cfg,
        &contours,
        &measurement_info(1, &sim.meta, "gate"),
        &InProcess {
            client: ClientTransport::Iceoryx2,
            replay: ReplayOptions {
                rate: Rate::Hz(rate),
                loops: 1,
                measurement_id: 1,
                drain_timeout: Duration::from_secs(20),
            },
            gate_idle_timeout: Duration::from_secs(10),
            gate,
            connect_timeout: Duration::from_secs(20),
            settle: Duration::ZERO,
        },
    );
    if let Some(cpus) = cpus_before {
        // Back to the CPUs of before for the rest of the bench.
        guvsort_service::realtime::apply(&RealtimeSection {
            cpus,
            ..RealtimeSection::default()
        });
    }
    let run = run.map_err(|e| anyhow!(e))?;
    let l = &run.replay.latency_us;
    let lq = |x: f64| {
        if l.is_empty() {
            0.0
        } else {
            l.value_at_quantile(x) as f64
        }
    };
    let e2e_us = [
        lq(0.5),
        lq(0.99),
        lq(0.999),
        if l.is_empty() { 0.0 } else { l.max() as f64 },
    ];
    let g = &run.gate;
    let j = &g.jitter_ns;
    let q = |x: f64| {
        if j.is_empty() {
            0.0
        } else {
            j.value_at_quantile(x) as f64 / 1e3
        }
    };
    let m = &g.margin_ns;
    let setup_ns = (GateSection::default().setup_us * 1e3) as i64;
    let late_share = [500.0, 1000.0, 2000.0]
        .iter()
        .map(|&d: &f64| {
            // Late at delay d ⇔ margin at the run's delay − (delay − d) < set-up.
            let x = setup_ns + ((delay_us - d) * 1e3) as i64;
            (d, m.share_below(x))
        })
        .collect();
    Ok(JitterRow {
        rate_hz: rate,
        wait: wait.name(),
        realtime,
        realtime_line: if realtime {
            format!(
                "serve {}; replayer/gate {}",
                run.summary.realtime.line(),
                replayer_rt.map(|r| r.line()).unwrap_or_default()
            )
        } else {
            String::new()
        },
        events: g.decisions,
        fired: g.counts.fired,
        late: g.counts.late,
        jitter_us: [
            q(0.5),
            q(0.99),
            q(0.999),
            if j.is_empty() {
                0.0
            } else {
                j.max() as f64 / 1e3
            },
        ],
        margin_us: [
            m.quantile(0.5).map_or(0.0, |v| v as f64 / 1e3),
            m.min().map_or(0.0, |v| v as f64 / 1e3),
        ],
        late_share,
        e2e_us,
        e2e_decisions: run.replay.decisions,
        e2e_sent: run.replay.sent,
    })
}

/// The whole section.
pub fn gate_bench(quick: bool, log: &mut dyn FnMut(&str)) -> Result<GateBench> {
    log("gate: purity and yield against the rate (simulated clock)");
    let (scene_events, quality) = quality_curve(quick)?;
    let delay_us = 5000.0;
    let mut jitter = Vec::new();
    let runs: Vec<(f64, WaitSetting, bool)> = if !cfg!(feature = "iceoryx2") {
        log("gate: no live rows (built without iceoryx2)");
        Vec::new()
    } else if quick {
        vec![(4000.0, WaitSetting::Sleep, false)]
    } else {
        let mut v = Vec::new();
        for rt in [false, true] {
            for rate in [1000.0, 4000.0] {
                for w in [WaitSetting::Sleep, WaitSetting::Spin] {
                    v.push((rate, w, rt));
                }
            }
        }
        v
    };
    for (k, (rate, w, rt)) in runs.into_iter().enumerate() {
        let n = if quick {
            1000
        } else {
            (rate * 3.0) as usize + 500
        };
        log(&format!(
            "gate: live jitter at {rate} events/s, wait {}, realtime {}",
            w.name(),
            if rt { "on" } else { "off" }
        ));
        jitter.push(live_run(rate, n, w, rt, delay_us, &format!("g{k}"))?);
    }
    Ok(GateBench {
        scene_events,
        quality,
        jitter,
        run_delay_us: delay_us,
    })
}

fn pct(v: Option<f64>) -> String {
    v.map_or("-".into(), |x| format!("{:.1} %", 100.0 * x))
}

/// The section of `report.md`.
pub fn gate_md(g: &GateBench) -> String {
    let mut r = String::new();
    let _ = writeln!(r, "## Gate: purity, yield, timing\n");
    let _ = writeln!(r, "**Purity and yield against the rate.** The sorter's decisions on {} events of the `mixed` scene (prior model; target: stiff), their events arriving at Poisson times at each rate, read by the gate {SIM_LATENCY_US} µs after acquisition, on a simulated clock (`gate::quality::simulate_gate`: the same scheduler as the live gate, deterministic). Pulse = window = {SIM_WINDOW_US} µs. The sorted fraction is every event inside a fired pulse's window; purity and yield are against the scene's truth (`gate_quality.svg`).\n", g.scene_events);
    let _ = writeln!(r, "| mode | events/s | purity | yield | pulses | aborted | sorted |\n|---|---:|---:|---:|---:|---:|---:|");
    for p in &g.quality {
        let _ = writeln!(
            r,
            "| {} | {:.0} | {} | {} | {} | {} | {} |",
            p.mode,
            p.rate_hz,
            pct(p.purity),
            pct(p.yield_),
            p.pulses,
            p.aborted,
            p.sorted
        );
    }
    let _ = writeln!(r, "\n**Fire timing, live.** `serve` + gate + paced replay in one process over iceoryx2 (event-driven sorter, background warm-up: the first 500 events are WARMUP, not sorted), gate in yield mode with a {:.0} µs transit delay, set-up 50 µs. Jitter = fired − target time of each pulse (the gate's own clock reads: what a pulse driver called from the gate loop would see). The late share at 0.5, 1 and 2 ms of delay is read off the same run's decision margins (late ⇔ margin − (run delay − delay) < set-up). Realtime on: serve pinned to CPU 1 with SCHED_FIFO 10, the replayer and the gate on CPU 0. The e2e columns are the same run's send → decision latency as the replayer saw it (the e2e rows with and without realtime): rows of one rate and wait differ only in the realtime setting, so compare them, not the absolute numbers, on a shared machine.\n", g.run_delay_us);
    let _ = writeln!(r, "| events/s | wait | realtime | fired | late | jitter p50 / p99 / p99.9 / max (µs) | margin p50 / min (µs) | late at 0.5 / 1 / 2 ms | e2e decisions / sent | e2e p50 / p99 / p99.9 / max (µs) |\n|---:|---|---|---:|---:|---|---|---|---:|---|");
    for j in &g.jitter {
        let _ = writeln!(
            r,
            "| {:.0} | {} | {} | {} | {} | {:.1} / {:.1} / {:.1} / {:.1} | {:.0} / {:.0} | {} | {} / {} | {:.0} / {:.0} / {:.0} / {:.0} |",
            j.rate_hz,
            j.wait,
            if j.realtime { "on" } else { "off" },
            j.fired,
            j.late,
            j.jitter_us[0],
            j.jitter_us[1],
            j.jitter_us[2],
            j.jitter_us[3],
            j.margin_us[0],
            j.margin_us[1],
            j.late_share
                .iter()
                .map(|(_, s)| format!("{:.2} %", 100.0 * s))
                .collect::<Vec<_>>()
                .join(" / "),
            j.e2e_decisions,
            j.e2e_sent,
            j.e2e_us[0],
            j.e2e_us[1],
            j.e2e_us[2],
            j.e2e_us[3],
        );
    }
    for j in g.jitter.iter().filter(|j| j.realtime).take(1) {
        let _ = writeln!(r, "\nRealtime as granted: {}", j.realtime_line);
    }
    r
}

/// `gate_quality.svg`: purity (solid) and yield (dashed) against the rate, per mode.
pub fn gate_plot(g: &GateBench) -> String {
    use guvsort_io::plot::{line_plot, Series};
    let mut series = Vec::new();
    for m in MODES {
        let pts = |f: &dyn Fn(&QualityPoint) -> Option<f64>| {
            g.quality
                .iter()
                .filter(|p| p.mode == m.name())
                .filter_map(|p| f(p).map(|v| (p.rate_hz, 100.0 * v)))
                .collect::<Vec<_>>()
        };
        series.push(Series {
            name: format!("{} purity", m.name()),
            pts: pts(&|p| p.purity),
            dashed: false,
            markers: true,
        });
        series.push(Series {
            name: format!("{} yield", m.name()),
            pts: pts(&|p| p.yield_),
            dashed: true,
            markers: true,
        });
    }
    line_plot(
        "sorted fraction against the truth (mixed scene, target stiff)",
        "events/s (Poisson)",
        "%",
        &series,
        false,
        false,
        None,
    )
}
