//! The transport loop around a [`Sorter`]: receive, decide, publish, learn, report.
//!
//! One thread does everything, in this order per event: receive (a reference into the
//! transport's buffer, no copy) → [`Sorter::decide`] → publish the decision on every
//! configured sink → [`Sorter::learn`]. Between batches of events it accounts for what
//! the transport lost (gaps in `event_index`, full queues, malformed payloads — each a
//! drop reason) and emits a population report every `population.report_interval_ms`.
//!
//! # Shutdown
//! SIGINT or SIGTERM (or [`ServeOptions::stop`]) ends the loop after the events already
//! received are decided; then the final report is published and returned. With
//! `transport.idle_timeout_ms > 0` the loop also ends after that long without events,
//! and [`ServeOptions::max_events`] ends it after so many events.

use super::config::{SorterConfig, TransportKind, WaitMode};
use super::{Counters, ServiceError, Sorter};
use crate::mixture::Gmm;
use crate::transport::{DecisionSink, EventSource, Incoming, ServiceNames, TransportError};
use guvsort_proto::{DropReason, PopulationReport};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

static SIGNALLED: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    SIGNALLED.store(true, Ordering::SeqCst);
}

/// Makes SIGINT and SIGTERM set a flag that [`serve`] checks (no other effect).
pub fn install_signal_handlers() {
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
    unsafe {
        libc::signal(libc::SIGINT, on_signal as *const () as libc::sighandler_t);
        libc::signal(libc::SIGTERM, on_signal as *const () as libc::sighandler_t);
    }
}

/// Whether SIGINT/SIGTERM arrived since start.
pub fn signalled() -> bool {
    SIGNALLED.load(Ordering::SeqCst)
}

/// Options of one [`serve`] run beyond the scene config.
#[derive(Debug, Clone, Default)]
pub struct ServeOptions {
    /// Stop after this many events (decided or dropped).
    pub max_events: Option<u64>,
    /// Set to stop the loop from another thread.
    pub stop: Option<Arc<AtomicBool>>,
    /// Start from this model instead of warming up.
    pub prior: Option<Gmm>,
    /// Called with each population report (e.g. to print a live line).
    pub verbose: bool,
}

/// What a [`serve`] run did.
#[derive(Debug, Clone)]
pub struct ServeSummary {
    pub counters: Counters,
    pub final_report: PopulationReport,
    /// Decisions a sink could not take (transport failure); they were decided and counted.
    pub decisions_unsent: u64,
    pub reports_sent: u64,
    pub model: Option<Gmm>,
    pub elapsed: Duration,
}

/// Why serving stopped with an error.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ServeError {
    #[error(transparent)]
    Service(#[from] ServiceError),
    #[error("transport: {0}")]
    Transport(#[from] TransportError),
    #[error("transport {0:?} is not built into this binary (cargo feature {0:?})")]
    NotBuilt(&'static str),
}

/// Transports opened once per run: one zenoh session serves every zenoh port.
struct Transports {
    #[cfg(feature = "zenoh")]
    zenoh: Option<crate::transport::zenoh::Session>,
}

impl Transports {
    fn open(cfg: &SorterConfig, names: &ServiceNames) -> Result<Self, ServeError> {
        let uses_zenoh = cfg.transport.input == TransportKind::Zenoh || cfg.transport.decisions.contains(&TransportKind::Zenoh) || cfg.transport.reports.contains(&TransportKind::Zenoh);
        #[cfg(feature = "zenoh")]
        {
            let zenoh = if uses_zenoh {
                let sc = crate::transport::zenoh::SessionConfig { listen: cfg.zenoh.listen.clone(), connect: cfg.zenoh.connect.clone() };
                Some(crate::transport::zenoh::Session::open(names, &sc)?)
            } else {
                None
            };
            Ok(Transports { zenoh })
        }
        #[cfg(not(feature = "zenoh"))]
        {
            let _ = names;
            if uses_zenoh {
                return Err(ServeError::NotBuilt("zenoh"));
            }
            Ok(Transports {})
        }
    }

    fn source(&self, cfg: &SorterConfig, names: &ServiceNames) -> Result<Box<dyn EventSource>, ServeError> {
        let _ = names;
        match cfg.transport.input {
            #[cfg(feature = "iceoryx2")]
            TransportKind::Iceoryx2 => {
                use crate::transport::iceoryx2 as iox;
                let mode = match cfg.transport.wait {
                    WaitMode::Busy => iox::WaitMode::BusyPoll,
                    WaitMode::Event => iox::WaitMode::EventDriven,
                };
                Ok(Box::new(iox::Source::new(names, mode)?))
            }
            #[cfg(not(feature = "iceoryx2"))]
            TransportKind::Iceoryx2 => Err(ServeError::NotBuilt("iceoryx2")),
            #[cfg(feature = "zenoh")]
            TransportKind::Zenoh => {
                let s = self.zenoh.as_ref().ok_or(ServeError::NotBuilt("zenoh"))?;
                Ok(Box::new(crate::transport::zenoh::Source::new(s, Default::default())?))
            }
            #[cfg(not(feature = "zenoh"))]
            TransportKind::Zenoh => Err(ServeError::NotBuilt("zenoh")),
        }
    }

    fn sink(&self, kind: TransportKind, cfg: &SorterConfig, names: &ServiceNames) -> Result<Box<dyn DecisionSink>, ServeError> {
        let _ = (cfg, names);
        match kind {
            #[cfg(feature = "iceoryx2")]
            TransportKind::Iceoryx2 => Ok(Box::new(crate::transport::iceoryx2::Sink::new(names)?)),
            #[cfg(not(feature = "iceoryx2"))]
            TransportKind::Iceoryx2 => Err(ServeError::NotBuilt("iceoryx2")),
            #[cfg(feature = "zenoh")]
            TransportKind::Zenoh => {
                let s = self.zenoh.as_ref().ok_or(ServeError::NotBuilt("zenoh"))?;
                let o = crate::transport::zenoh::SinkOptions { block_when_congested: cfg.zenoh.block_when_congested };
                Ok(Box::new(crate::transport::zenoh::Sink::new(s, o)?))
            }
            #[cfg(not(feature = "zenoh"))]
            TransportKind::Zenoh => Err(ServeError::NotBuilt("zenoh")),
        }
    }
}

/// Runs the live service until stopped.
///
/// # Errors
/// A transport that cannot be set up (names, incompatible payload types) or fails, or
/// an invalid configuration or prior.
pub fn serve(cfg: &SorterConfig, opts: ServeOptions) -> Result<ServeSummary, ServeError> {
    let names = ServiceNames::new(&cfg.transport.service_prefix, &cfg.instrument)?;
    let mut sorter = Sorter::new(cfg.clone(), opts.prior.clone())?;
    let transports = Transports::open(cfg, &names)?;
    let mut source = transports.source(cfg, &names)?;
    // One sink per transport; each carries decisions, reports, or both.
    let mut kinds: Vec<TransportKind> = cfg.transport.decisions.clone();
    for k in &cfg.transport.reports {
        if !kinds.contains(k) {
            kinds.push(*k);
        }
    }
    let mut sinks: Vec<(Box<dyn DecisionSink>, bool, bool)> = Vec::new();
    for k in kinds {
        let s = transports.sink(k, cfg, &names)?;
        sinks.push((s, cfg.transport.decisions.contains(&k), cfg.stages.population && cfg.transport.reports.contains(&k)));
    }
    let started = Instant::now();
    let interval = Duration::from_millis(cfg.population.report_interval_ms.max(1));
    let idle = (cfg.transport.idle_timeout_ms > 0).then(|| Duration::from_millis(cfg.transport.idle_timeout_ms));
    let mut last_report = Instant::now();
    let mut last_event = Instant::now();
    let mut seen = LossSeen::default();
    let mut decisions_unsent = 0u64;
    let mut reports_sent = 0u64;
    let stop_requested = || signalled() || opts.stop.as_ref().is_some_and(|s| s.load(Ordering::Relaxed));
    loop {
        let mut got_event = false;
        let r = source.wait(Duration::from_millis(20), &mut |m| match m {
            Incoming::Measurement(info) => match sorter.on_measurement(&info, &cfg.measurement) {
                Ok(meas) => {
                    if opts.verbose {
                        eprintln!("measurement {}: pixel {} µm, flow {} µL/s, channel {} µm, viscosity {:.3} mPa·s", info.measurement_id, meas.pixel_size_um, meas.flow_rate_ul_s, meas.channel_width_um, meas.viscosity_mpa_s);
                    }
                }
                Err(e) => eprintln!("guvsort serve: {e} — its events will be rejected as UNKNOWN_MEASUREMENT"),
            },
            Incoming::Event(ev) => {
                got_event = true;
                let recv = super::monotonic_ns();
                let (d, learn) = sorter.decide(ev, recv);
                for (s, dec, _) in sinks.iter_mut() {
                    if *dec && s.send_decision(&d).is_err() {
                        decisions_unsent += 1;
                    }
                }
                if let Err(e) = sorter.learn(learn) {
                    eprintln!("guvsort serve: warm-up fit failed ({e}); warming up again");
                }
            }
        });
        match r {
            Ok(_) | Err(TransportError::Interrupted) => {}
            Err(e) => return Err(e.into()),
        }
        if let Err(e) = sorter.poll_background() {
            eprintln!("guvsort serve: warm-up fit failed ({e}); warming up again");
        }
        // What the transport lost counts as received and dropped.
        let st = source.stats();
        for (now, before, reason) in [(st.sequence_gaps, &mut seen.gaps, DropReason::SEQUENCE_GAP), (st.queue_full, &mut seen.queue_full, DropReason::QUEUE_FULL), (st.malformed, &mut seen.malformed, DropReason::MALFORMED)] {
            if now > *before {
                sorter.count_drop(reason, now - *before);
                *before = now;
            }
        }
        if got_event {
            last_event = Instant::now();
        }
        if cfg.stages.population && last_report.elapsed() >= interval {
            last_report = Instant::now();
            let rep = sorter.report();
            for (s, _, rep_on) in sinks.iter_mut() {
                if *rep_on && s.send_report(&rep).is_ok() {
                    reports_sent += 1;
                }
            }
            if opts.verbose {
                eprintln!("{}", report_line(&rep));
            }
        }
        let done = opts.max_events.is_some_and(|m| sorter.counters().events_in >= m);
        if done || stop_requested() || idle.is_some_and(|t| last_event.elapsed() >= t) {
            break;
        }
    }
    let final_report = sorter.report();
    for (s, _, rep_on) in sinks.iter_mut() {
        if *rep_on && s.send_report(&final_report).is_ok() {
            reports_sent += 1;
        }
    }
    Ok(ServeSummary { counters: sorter.counters().clone(), final_report, decisions_unsent, reports_sent, model: sorter.model(), elapsed: started.elapsed() })
}

/// Transport loss counters already accounted to the sorter.
#[derive(Default)]
struct LossSeen {
    gaps: u64,
    queue_full: u64,
    malformed: u64,
}

/// One line summarising a report, for logs.
pub fn report_line(r: &PopulationReport) -> String {
    let mut s = format!("report {}: {} events", r.report_index, r.events_in);
    for (i, c) in r.classes().iter().enumerate() {
        s.push_str(&format!("; class {i}: n {} w {:.2} K {:.3} N/m", c.n, c.weight, c.k_running));
    }
    s
}
