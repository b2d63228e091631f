//! The in-process sort path of `guvsort demo` (replay → serve → gate) as a test
//! harness, over either transport, plus the batch analysis of the same events.
//!
//! Everything is loopback, every test has its own iceoryx2 service prefix (pid + test
//! name) and, for zenoh, its own free TCP port; every wait is bounded. The replay uses
//! flow control (`Rate::Max`, at most `WINDOW` events in flight, below the events
//! service's 128-slot buffer) so that a slow (debug, shared-core) sorter loses nothing
//! by design; no assertion depends on timing.
#![allow(dead_code)]

use guvsort::analysis::{self, Analysis, AnalysisConfig};
use guvsort::client::{self, ClientTransport, Rate, ReplayOptions, ReplayStats};
use guvsort::gate::{GateSection, GateStats, Mode};
use guvsort::measurement::{Measurement, Overrides};
use guvsort::mixture::Components;
use guvsort::service::config::{SorterConfig, TransportKind, WaitMode};
use guvsort::service::harness::{self, InProcess};
use guvsort::service::serve::ServeSummary;
use guvsort::simulate::SimMeasurement;
use guvsort_proto::ReasonCode;
use std::time::Duration;

pub const WINDOW: usize = 32;
pub const TIMEOUT: Duration = Duration::from_secs(60);
pub const INSTRUMENT: &str = "e2e";

pub fn prefix(test: &str) -> String {
    format!("guvsort-test/{}-{}", std::process::id(), test)
}

pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Which transport carries events and decisions.
#[derive(Debug, Clone)]
pub enum Via {
    Iceoryx2,
    /// The sorter listens on this endpoint; clients connect to it.
    Zenoh(String),
}

/// The demo's scene config, made deterministic: warm-up fitted in line, no deadline
/// (a debug build on a shared machine must not turn decisions into DEADLINE).
pub fn config(test: &str, via: &Via, components: usize) -> SorterConfig {
    let mut cfg = SorterConfig {
        instrument: INSTRUMENT.into(),
        ..SorterConfig::default()
    };
    cfg.transport.service_prefix = prefix(test);
    cfg.transport.wait = WaitMode::Event;
    cfg.transport.reports = vec![];
    match via {
        Via::Iceoryx2 => {
            cfg.transport.input = TransportKind::Iceoryx2;
            cfg.transport.decisions = vec![TransportKind::Iceoryx2];
        }
        Via::Zenoh(ep) => {
            cfg.transport.input = TransportKind::Zenoh;
            cfg.transport.decisions = vec![TransportKind::Zenoh];
            cfg.zenoh.listen = vec![ep.clone()];
            cfg.zenoh.block_when_congested = true;
        }
    }
    cfg.mixture.components = Components::Fixed(components);
    cfg.warmup.events = 500;
    cfg.warmup.background = false;
    cfg.refit.enabled = false;
    cfg.policy.deadline_us = 0;
    cfg
}

fn client_transport(via: &Via) -> ClientTransport {
    match via {
        Via::Iceoryx2 => ClientTransport::Iceoryx2,
        Via::Zenoh(ep) => ClientTransport::Zenoh {
            listen: vec![],
            connect: vec![ep.clone()],
            security: Default::default(),
            mode: Default::default(),
        },
    }
}

/// What one live run gave.
pub struct Run {
    pub replay: ReplayStats,
    pub summary: ServeSummary,
    pub gate: GateStats,
}

/// serve (thread) + gate (thread) + replay of `sim`'s contours: the harness of
/// `guvsort demo` (`guvsort::service::harness`), flow-controlled.
pub fn run(cfg: &SorterConfig, via: &Via, sim: &SimMeasurement) -> Run {
    let contours: Vec<_> = sim.events.iter().map(|e| e.contour.clone()).collect();
    let info = client::measurement_info(1, &sim.meta, INSTRUMENT);
    let r = harness::run(
        cfg,
        &contours,
        &info,
        &InProcess {
            client: client_transport(via),
            replay: ReplayOptions {
                rate: Rate::Max { window: WINDOW },
                loops: 1,
                measurement_id: 1,
                drain_timeout: TIMEOUT,
            },
            gate_idle_timeout: Duration::from_secs(30),
            // Decisions come flow-controlled, so the acquisition times are those of
            // the sends. With a second of transit only the events in flight while the
            // sorter fits in line (the warm-up, a refit: seconds in a debug build) can
            // be late; yield mode aborts nothing.
            gate: GateSection {
                mode: Mode::Yield,
                delay_us: Some(1e6),
                poll_us: 500.0,
                ..GateSection::default()
            },
            connect_timeout: TIMEOUT,
            // zenoh: the sorter's decision publisher must have learnt of both
            // subscribers before the first decision (a put before that is dropped).
            // The link is up once the sorter's event subscriber is seen; declarations
            // travel on it in order.
            settle: match via {
                Via::Zenoh(_) => Duration::from_millis(300),
                Via::Iceoryx2 => Duration::ZERO,
            },
        },
    )
    .unwrap_or_else(|e| panic!("in-process run: {e}"));
    Run {
        replay: r.replay,
        summary: r.summary,
        gate: r.gate,
    }
}

/// The batch method (`analyze`) on the same events.
pub fn batch(sim: &SimMeasurement, components: usize) -> Analysis {
    let contours: Vec<_> = sim.events.iter().map(|e| e.contour.clone()).collect();
    let meas = Measurement::resolve(&sim.meta, &Overrides::default()).unwrap();
    let acfg = AnalysisConfig {
        components: Components::Fixed(components),
        ..AnalysisConfig::default()
    };
    analysis::analyze(
        &analysis::measure(contours.iter().map(Vec::as_slice), meas.pixel_size_um),
        &meas,
        &acfg,
    )
    .unwrap()
}

/// (agreeing, compared): post-warm-up events classified live and by the batch.
pub fn agreement(st: &ReplayStats, batch: &Analysis) -> (u64, u64) {
    let (mut agree, mut total) = (0, 0);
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
    (agree, total)
}

/// Every event exactly one decision, nothing dropped; then agreement and K.
pub fn check(name: &str, r: &Run, batch: &Analysis, n: u64) {
    let c = &r.summary.counters;
    assert_eq!(r.replay.sent, n);
    assert_eq!(
        (r.replay.missing, r.replay.duplicates, r.replay.unexpected),
        (0, 0, 0),
        "{name}: replay"
    );
    assert!(r.replay.per_event.iter().all(Option::is_some));
    assert_eq!(c.events_in, n, "{name}");
    assert_eq!(c.events_in, c.decided() + c.dropped(), "{name}");
    assert_eq!(c.dropped(), 0, "{name}: drops {:?}", c.drops);
    assert_eq!(r.summary.decisions_unsent, 0, "{name}");
    assert_eq!(r.gate.decisions, n, "{name}: gate");
    let sorts = r
        .replay
        .per_event
        .iter()
        .flatten()
        .filter(|d| d.verdict == guvsort_proto::Verdict::Sort.code())
        .count() as u64;
    let g = r.gate.counts;
    assert!(g.balanced() && g.pending == 0, "{name}: gate counts {g:?}");
    assert_eq!(g.not_target, n - sorts, "{name}: gate");
    // Every SORT is a pulse, or a late one: decided more than the transit after its
    // acquisition, which only the ≤ WINDOW events in flight during an in-line fit are.
    assert_eq!(g.fired + g.late, sorts, "{name}: one pulse per SORT: {g:?}");
    assert!(
        g.late <= 2 * WINDOW as u64,
        "{name}: {} late: {g:?}",
        g.late
    );
    assert_eq!((g.aborted, g.dropped), (0, 0), "{name}: {g:?}");

    let (agree, total) = agreement(&r.replay, batch);
    let frac = agree as f64 / total.max(1) as f64;
    println!(
        "{name}: agreement with batch after warm-up {agree}/{total} = {:.4}",
        frac
    );
    assert!(
        total > 1000,
        "{name}: only {total} post-warm-up events compared"
    );
    assert!(frac >= 0.99, "{name}: agreement {frac:.4} < 0.99");

    let classes = r.summary.final_report.classes();
    assert_eq!(
        classes.len(),
        batch.populations.len(),
        "{name}: live vs batch class count"
    );
    for (i, p) in batch.populations.iter().enumerate() {
        if p.role != analysis::Role::Vesicle {
            continue;
        }
        let kb = p.k_collective.expect("batch K");
        let kl = classes[i].k_running;
        let err = (kl - kb).abs() / kb;
        println!(
            "{name}: class {i}: running K {kl:.4} N/m vs batch collective {kb:.4} N/m: {:+.2} %",
            100.0 * (kl - kb) / kb
        );
        assert_eq!(
            classes[i].flags & guvsort_proto::class_flags::NO_K_RUNNING,
            0,
            "{name}: class {i} has no running K"
        );
        assert!(
            err < 0.05,
            "{name}: class {i}: running K {kl} vs batch {kb}: {:.1} % off",
            100.0 * err
        );
    }
}
