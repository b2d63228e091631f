//! The transport loop around a [`Sorter`]: receive, decide, publish, learn, report.
//!
//! One thread does everything, in this order per event: receive (a reference into the
//! transport's buffer, no copy) → [`Sorter::decide`] → publish the decision on every
//! configured sink → [`Sorter::learn`]. Between batches of events it accounts for what
//! the transport lost (gaps in `event_index`, full queues, malformed payloads — each a
//! drop reason) and emits a population report every `population.report_interval_ms`.
//!
//! # What it has to say
//! Through the `log` crate, never by printing: warnings (a measurement rejected, a
//! publisher gone, a failed fit, events counted as SHUTDOWN), information (dashboard
//! address, resumed state, stale peers removed, model changes) and, at debug level,
//! each measurement's resolved values and a line per population report. The binary
//! prints them on stderr (`guvsort serve: …`; the debug lines with `--verbose`).
//!
//! # Shutdown
//! [`ServeOptions::stop`] (which the binary sets on SIGINT or SIGTERM) ends the loop
//! after the events already received are decided; events that arrived in the
//! transport's queue but were not yet taken are then counted as `SHUTDOWN` drops (and
//! gaps found meanwhile as `SEQUENCE_GAP`); then the final report is published and
//! returned.
//!
//! # Faults of the peers
//! About twice a second, between batches, the loop calls [`EventSource::maintain`]:
//! over iceoryx2 it removes the resources of dead nodes (a SIGKILLed replayer or gate —
//! a killed gate's subscriber would otherwise stay connected with a full buffer, and
//! every decision would be a discarded copy for it) and says (log) when the number
//! of event publishers changes. A publisher that goes away changes nothing else: the
//! model, the counters and the known measurements stay, and the next publisher's events
//! are decided with them (a restarted acquisition should use a new measurement id, or
//! continue the indices: an index at or below the last one decided for its measurement
//! is `DUPLICATE_INDEX`). A slow or stopped gate costs only its own copies
//! ([`ServeSummary::decisions_discarded`], `RECEIVER_FULL`); a zenoh peer that goes away
//! costs only the reports (and zenoh decisions) sent meanwhile — zenoh reconnects to
//! `connect` endpoints by itself. `tests/it/live_faults.rs` exercises all three. With
//! `transport.idle_timeout_ms > 0` the loop also ends after that long without events
//! (proven by a wait that starts after the timeout and finds nothing: a serve paused
//! for longer takes what queued up meanwhile first), and [`ServeOptions::max_events`]
//! ends it after so many events.
//!
//! # Recording (`[record]`, `serve --record OUT.rtdc`)
//! After a decision has been sent on every sink, the event — its contour, the shape
//! features [`Sorter::decide`] computed ([`Sorter::last_features`]; NaN for an event
//! rejected before they existed), its camera frame, its time since the first recorded
//! event, and the decision — is offered to a [`guvsort_io::record::Recorder`] with
//! `try_record_u16`, which never blocks: what it refuses is counted and returned as
//! [`ServeSummary::record_dropped`] (the serve JSON's `record_dropped`). Rejected
//! events are recorded too (their userdef verdict/reason say why).
//!
//! The recorder is created on the first accepted measurement: its pixel size, flow
//! rate, channel width, medium and temperature are the file's metadata, the effective
//! configuration (`toml::to_string`) is its `guvsort-config` log. Events decided before
//! any measurement was accepted (all `UNKNOWN_MEASUREMENT`) are not recorded. If
//! segments of an earlier run that did not finish are found for the path at start (a
//! failing recovery is the run's error), they are first merged by
//! [`guvsort_io::record::recover`] and the merged file is moved aside to
//! `<stem>.recovered-<n>.rtdc` (said on stderr; [`ServeSummary::recovered`]), so that
//! this run's recording does not overwrite it. A finished recording already at the path
//! (a restart with the same `--record`) is moved aside the same way, to
//! `<stem>.previous-<n>.rtdc`: no run replaces another's file. A recorder that cannot
//! start is said on stderr and the service runs on without recording. At shutdown the
//! recorder is finished with the final report (a failing merge is the run's error; the
//! segments stay for `recover`).
//!
//! # Persisted state (`[state]`, `serve --state PATH`)
//! At start, if the state file exists, it is read and [`Sorter::restore`]d (said on
//! stderr: "resumed from PATH: N events learned, …"; no warm-up then, and a prior is
//! ignored); a file that cannot be read, parsed or used is the run's error
//! ([`ServeError::Resume`], exit code 3), never a silent fresh start. While serving,
//! every `state.interval_s` (and only if events came since the last one) the loop
//! takes a [`Sorter::snapshot`] between batches and hands it to a writer thread
//! (`try_send` on a one-slot channel: a slow disk skips a persist, it never holds up
//! the sort path), which writes it atomically ([`guvsort_io::state::write`]). At
//! shutdown the final state is written and waited for; a failing final write is the
//! run's error ([`ServeError::Persist`]). The format: [`crate::state`].
//!
//! # Dashboard (`[dashboard]`, feature `dashboard`)
//! With `dashboard.http` set, the process serves the live page itself
//! ([`crate::dashboard::DashboardServer`]) and feeds it in-process: every
//! `events_every`-th decision through an [`crate::dashboard::EventBatcher`], and each
//! population report as a [`crate::dashboard::DashboardReport`] with the sorter's own
//! running fit lines ([`Sorter::class_lines`]), the decision latency p50/p99.9 since the
//! previous report (`send_ns − recv_ns`), and `record_dropped`. The feed's `try_send`
//! never blocks; what it refuses is counted by the dashboard.

use super::config::{SorterConfig, TransportKind, WaitMode};
use super::state::SorterState;
use super::{Counters, ServiceError, Sorter};
use guvsort_core::features::Features;
use guvsort_core::measurement::Measurement;
use guvsort_core::mixture::Gmm;
use guvsort_io::record::{self, EventRecord, RecordError, RecordSender, Recorder, RecorderConfig};
use guvsort_io::rtdc_write::{EventFeatures, WriteMeta};
use guvsort_io::state::{self as persist, StateError};
use guvsort_proto::{ContourEvent, DropReason, MeasurementInfo, PopulationReport, SortDecision};
use guvsort_transport::{DecisionSink, EventSource, Incoming, ServiceNames, TransportError};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Options of one [`serve`] run beyond the scene config.
#[derive(Debug, Clone, Default)]
pub struct ServeOptions {
    /// Stop after this many events (decided or dropped) of this run (not counting the
    /// events of a resumed state).
    pub max_events: Option<u64>,
    /// Set to stop the loop from another thread (the binary's SIGINT/SIGTERM handler
    /// sets the one it passes; the library installs no signal handler).
    pub stop: Option<Arc<AtomicBool>>,
    /// Start from this model instead of warming up.
    pub prior: Option<Gmm>,
    /// Told the dashboard's address once it listens (`[dashboard] http` may use port 0).
    pub dashboard_addr: Option<crossbeam_channel::Sender<std::net::SocketAddr>>,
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
    /// Events the recorder refused (queue full or no buffer): `record_dropped`.
    pub record_dropped: u64,
    /// The finished recording, with `[record]`/`--record` (none if no measurement came).
    pub record: Option<guvsort_io::record::RecordSummary>,
    /// A recording found from an earlier crashed run and merged at start.
    pub recovered: Option<guvsort_io::record::RecordSummary>,
    /// The persisted state this run resumed from (`[state] path`).
    pub resumed: Option<Resumed>,
    /// State files written (periodic and final).
    pub state_writes: u64,
    /// Decision copies a sink discarded for a slow or stopped receiver (iceoryx2
    /// back-pressure, drop reason `RECEIVER_FULL`), summed over the sinks. The decisions
    /// themselves were made, counted and sent to every other receiver: these are not
    /// event drops and are not in `events_in == decisions + drops`.
    pub decisions_discarded: u64,
    /// Dead transport peers (e.g. a SIGKILLed replayer or gate) whose resources the
    /// periodic [`EventSource::maintain`] removed.
    pub dead_nodes_cleaned: u64,
    /// Times the number of connected event publishers fell (a replayer exited or died);
    /// the sorter keeps its model and counters and decides the next publisher's events.
    pub publishers_lost: u64,
    /// What `[realtime]` got from the system at start.
    pub realtime: crate::realtime::RealtimeReport,
}

/// What a run resumed from.
#[derive(Debug, Clone, PartialEq)]
pub struct Resumed {
    pub path: std::path::PathBuf,
    /// Events learned into the state ([`SorterState::events_learned`]).
    pub events_learned: u64,
    /// The cumulative `events_in` of the state (the counters continue from it).
    pub events_in: u64,
    /// Whether the state was past its warm-up.
    pub warmed_up: bool,
}

/// How often the loop calls [`EventSource::maintain`] (off the hot path).
const MAINTAIN_EVERY: Duration = Duration::from_millis(500);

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
    #[error("record: {0}")]
    Record(#[from] guvsort_io::record::RecordError),
    #[error("{0}")]
    Dashboard(String),
    /// The state file at start cannot be read, parsed or used (bad input).
    #[error("cannot resume: {0} (move the file away to start afresh)")]
    Resume(StateError),
    /// The final state could not be written.
    #[error("persist: {0}")]
    Persist(StateError),
}

/// Transports opened once per run: one zenoh session serves every zenoh port.
struct Transports {
    #[cfg(feature = "zenoh")]
    zenoh: Option<guvsort_transport::zenoh::Session>,
}

impl Transports {
    fn open(cfg: &SorterConfig, names: &ServiceNames) -> Result<Self, ServeError> {
        let uses_iceoryx2 = cfg.transport.input == TransportKind::Iceoryx2
            || cfg.transport.decisions.contains(&TransportKind::Iceoryx2)
            || cfg.transport.reports.contains(&TransportKind::Iceoryx2);
        // Refuse service files or directories another user could write into (events
        // or decisions injected through shared memory): guvsort_transport::shm_permissions.
        #[cfg(all(feature = "iceoryx2", unix))]
        if uses_iceoryx2 {
            guvsort_transport::shm_permissions::check()?;
        }
        let _ = uses_iceoryx2;
        let uses_zenoh = cfg.transport.input == TransportKind::Zenoh
            || cfg.transport.decisions.contains(&TransportKind::Zenoh)
            || cfg.transport.reports.contains(&TransportKind::Zenoh);
        #[cfg(feature = "zenoh")]
        {
            let zenoh = if uses_zenoh {
                let z = &cfg.zenoh;
                let sc = guvsort_transport::zenoh::SessionConfig {
                    listen: z.listen.clone(),
                    connect: z.connect.clone(),
                    mode: match z.mode {
                        crate::config::ZenohMode::Peer => guvsort_transport::ZenohMode::Peer,
                        crate::config::ZenohMode::Client => guvsort_transport::ZenohMode::Client,
                    },
                    security: guvsort_transport::ZenohSecurity {
                        root_ca: z.tls_root_ca.clone(),
                        certificate: z.tls_certificate.clone(),
                        private_key: z.tls_private_key.clone(),
                        user: z.user.clone(),
                        password_file: z.password_file.clone(),
                    },
                };
                Some(guvsort_transport::zenoh::Session::open(names, &sc)?)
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

    fn source(
        &self,
        cfg: &SorterConfig,
        names: &ServiceNames,
    ) -> Result<Box<dyn EventSource>, ServeError> {
        let _ = names;
        match cfg.transport.input {
            #[cfg(feature = "iceoryx2")]
            TransportKind::Iceoryx2 => {
                use guvsort_transport::iceoryx2 as iox;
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
                Ok(Box::new(guvsort_transport::zenoh::Source::new(
                    s,
                    Default::default(),
                )?))
            }
            #[cfg(not(feature = "zenoh"))]
            TransportKind::Zenoh => Err(ServeError::NotBuilt("zenoh")),
        }
    }

    fn sink(
        &self,
        kind: TransportKind,
        cfg: &SorterConfig,
        names: &ServiceNames,
    ) -> Result<Box<dyn DecisionSink>, ServeError> {
        let _ = (cfg, names);
        match kind {
            #[cfg(feature = "iceoryx2")]
            TransportKind::Iceoryx2 => Ok(Box::new(guvsort_transport::iceoryx2::Sink::new(names)?)),
            #[cfg(not(feature = "iceoryx2"))]
            TransportKind::Iceoryx2 => Err(ServeError::NotBuilt("iceoryx2")),
            #[cfg(feature = "zenoh")]
            TransportKind::Zenoh => {
                let s = self.zenoh.as_ref().ok_or(ServeError::NotBuilt("zenoh"))?;
                let o = guvsort_transport::zenoh::SinkOptions {
                    block_when_congested: cfg.zenoh.block_when_congested,
                };
                Ok(Box::new(guvsort_transport::zenoh::Sink::new(s, o)?))
            }
            #[cfg(not(feature = "zenoh"))]
            TransportKind::Zenoh => Err(ServeError::NotBuilt("zenoh")),
        }
    }
}

/// One transport's sink and what it carries: every sink carries the measurement
/// statuses; decisions and reports where the config says so.
struct Output {
    sink: Box<dyn DecisionSink>,
    decisions: bool,
    reports: bool,
}

impl Output {
    /// One sink per transport; each carries decisions, reports, or both. The input's
    /// transport carries the measurement status back to the acquisition.
    fn open_all(
        transports: &Transports,
        cfg: &SorterConfig,
        names: &ServiceNames,
    ) -> Result<Vec<Output>, ServeError> {
        let mut kinds: Vec<TransportKind> = cfg.transport.decisions.clone();
        for k in cfg.transport.reports.iter().chain([&cfg.transport.input]) {
            if !kinds.contains(k) {
                kinds.push(*k);
            }
        }
        kinds
            .into_iter()
            .map(|k| {
                Ok(Output {
                    sink: transports.sink(k, cfg, names)?,
                    decisions: cfg.transport.decisions.contains(&k),
                    reports: cfg.stages.population && cfg.transport.reports.contains(&k),
                })
            })
            .collect()
    }
}

/// The peers as the loop sees them, checked about twice a second
/// ([`EventSource::maintain`]): stale resources of dead peers removed, event
/// publishers coming and going (said, counted; nothing else changes).
struct PeerWatch {
    last: Instant,
    dead_nodes_cleaned: u64,
    publishers_lost: u64,
    publishers: Option<usize>,
}

impl PeerWatch {
    fn new() -> PeerWatch {
        PeerWatch {
            last: Instant::now(),
            dead_nodes_cleaned: 0,
            publishers_lost: 0,
            publishers: None,
        }
    }

    fn check(&mut self, source: &mut dyn EventSource, events_in: u64) {
        if self.last.elapsed() < MAINTAIN_EVERY {
            return;
        }
        self.last = Instant::now();
        let m = source.maintain();
        if m.dead_nodes_cleaned > 0 {
            self.dead_nodes_cleaned += m.dead_nodes_cleaned;
            log::info!("removed the stale resources of {} dead transport peer(s) (a process that died without cleaning up)", m.dead_nodes_cleaned);
        }
        // The first count is compared with 0: a publisher already there is news too.
        if let (before, Some(now)) = (self.publishers.unwrap_or(0), m.publishers) {
            if now < before {
                self.publishers_lost += 1;
                log::warn!("event publishers {before} -> {now} (a replayer or acquisition went away); keeping the model and counters, {events_in} events in so far");
            } else if now > before {
                log::info!("event publishers {before} -> {now}");
            }
        }
        self.publishers = m.publishers.or(self.publishers);
    }
}

/// Runs the live service until stopped.
///
/// # Errors
/// A transport that cannot be set up (names, incompatible payload types) or fails, or
/// an invalid configuration or prior.
pub fn serve(cfg: &SorterConfig, opts: ServeOptions) -> Result<ServeSummary, ServeError> {
    let names = ServiceNames::new(&cfg.transport.service_prefix, &cfg.instrument)?;
    // First, so that every thread started below (refit, transports, taps) inherits the
    // CPU affinity; SCHED_FIFO stays with this (the hot) thread.
    let realtime = crate::realtime::apply(&cfg.realtime);
    if realtime.any_refused() {
        log::warn!("{}", realtime.line());
    } else if !realtime.is_off() {
        log::info!("{}", realtime.line());
    }
    let mut sorter = Sorter::new(cfg.clone(), opts.prior.clone())?;
    let resumed = match &cfg.state.path {
        Some(p) => resume(p, &mut sorter, opts.prior.is_some()).map_err(ServeError::Resume)?,
        None => None,
    };
    // The taps, fed in this thread after each step; none may block it.
    let mut taps: Vec<Box<dyn Tap>> = Vec::new();
    if let Some(p) = &cfg.state.path {
        taps.push(Box::new(StateTap::start(p, cfg.state.interval_s)));
    }
    let events_at_start = sorter.counters().events_in;
    let transports = Transports::open(cfg, &names)?;
    let mut sinks = Output::open_all(&transports, cfg, &names)?;
    let config_text = toml::to_string(cfg).unwrap_or_else(|e| {
        format!("# the configuration could not be written as TOML: {e}\n{cfg:?}")
    });
    let mut rec = RecordTap::new(cfg, config_text);
    rec.recover_leftovers()?;
    taps.push(Box::new(rec));
    #[cfg(feature = "dashboard")]
    if let Some(d) = DashTap::start(cfg, opts.dashboard_addr.as_ref())? {
        taps.push(Box::new(d));
    }
    #[cfg(not(feature = "dashboard"))]
    if cfg.dashboard.http.is_some() {
        return Err(ServeError::NotBuilt("dashboard"));
    }
    // The input last, when everything else is ready: a publisher starts sending when it
    // sees this subscriber, and events that arrive before the loop runs wait in the
    // transport's bounded queue (zenoh: 1024) — a slow start (a debug build on a loaded
    // machine took long enough to fill it) lost a replay's events as QUEUE_FULL.
    let mut source = transports.source(cfg, &names)?;
    announce_rules(cfg);
    let started = Instant::now();
    let interval = Duration::from_millis(cfg.population.report_interval_ms.max(1));
    let mut idle = crate::idle::Idle::new(
        (cfg.transport.idle_timeout_ms > 0)
            .then(|| Duration::from_millis(cfg.transport.idle_timeout_ms)),
    );
    let mut last_report = Instant::now();
    let mut seen = LossSeen::default();
    let mut decisions_unsent = 0u64;
    let mut reports_sent = 0u64;
    let mut changes_logged = sorter.model_changes();
    let mut peers = PeerWatch::new();
    let stop_requested = || {
        opts.stop
            .as_ref()
            .is_some_and(|s| s.load(Ordering::Relaxed))
    };
    loop {
        let mut got_event = false;
        let timed_out = idle.before_look();
        source.yield_while_idle(sorter.fit_running());
        let r = source.wait(Duration::from_millis(20), &mut |m| match m {
            Incoming::Measurement(info) => {
                let (status, meas) = sorter.announce(&info);
                for o in sinks.iter_mut() {
                    if let Err(e) = o.sink.send_status(&status) {
                        log::warn!("measurement status: {e}");
                    }
                }
                match meas {
                    Some(meas) => {
                        {
                            log::debug!("measurement {}: pixel {} µm, flow {} µL/s, channel {} µm, viscosity {:.3} mPa·s ({})", info.measurement_id, meas.pixel_size_um, meas.flow_rate_ul_s, meas.channel_width_um, meas.viscosity_mpa_s, status.message());
                        }
                        for t in taps.iter_mut() {
                            t.on_measurement(&info, &meas);
                        }
                    }
                    None => log::warn!("measurement {} rejected: {} — its events will be rejected as UNKNOWN_MEASUREMENT", info.measurement_id, status.message()),
                }
            }
            Incoming::Event(ev) => {
                got_event = true;
                let recv = super::monotonic_ns();
                let (d, learn) = sorter.decide(ev, recv);
                for o in sinks.iter_mut() {
                    if o.decisions && o.sink.send_decision(&d).is_err() {
                        decisions_unsent += 1;
                    }
                }
                // Published: now the non-blocking taps (recorder, dashboard).
                for t in taps.iter_mut() {
                    t.on_decision(ev, &d, sorter.last_features());
                }
                if let Err(e) = sorter.learn(learn) {
                    log::warn!("learning failed: {e}");
                }
            }
        });
        match r {
            Ok(_) | Err(TransportError::Interrupted) => {}
            Err(e) => return Err(e.into()),
        }
        if let Err(e) = sorter.poll_background() {
            log::warn!("warm-up fit failed ({e}); warming up again");
        }
        if let Err(e) = sorter.poll_refit() {
            log::warn!("refit: {e}");
        }
        if sorter.model_changes() != changes_logged {
            changes_logged = sorter.model_changes();
            if let Some(c) = sorter.last_model_change() {
                log::info!("{}", c.describe());
            }
        }
        // What the transport lost counts as received and dropped.
        seen.account(&source.stats(), &mut sorter);
        let idle_now = idle.after_look(timed_out, got_event);
        peers.check(source.as_mut(), sorter.counters().events_in);
        if cfg.stages.population && last_report.elapsed() >= interval {
            last_report = Instant::now();
            let rep = sorter.report();
            for o in sinks.iter_mut() {
                if o.reports && o.sink.send_report(&rep).is_ok() {
                    reports_sent += 1;
                }
            }
            log::debug!("{}", report_line(&rep));
            let refused = taps.iter().map(|t| t.refused()).sum();
            for t in taps.iter_mut() {
                t.on_report(&rep, &sorter, refused);
            }
        }
        for t in taps.iter_mut() {
            t.tick(&sorter);
        }
        let done = opts
            .max_events
            .is_some_and(|m| sorter.counters().events_in - events_at_start >= m);
        if done || stop_requested() || idle_now {
            break;
        }
    }
    // Events that had arrived but were not taken when the loop ended are counted
    // (SHUTDOWN), not left in the transport's queue unaccounted for.
    let mut pending = 0u64;
    if let Err(e) = source.poll(&mut |m| pending += u64::from(matches!(m, Incoming::Event(_)))) {
        log::warn!("at shutdown: {e}");
    }
    if pending > 0 {
        sorter.count_drop(DropReason::SHUTDOWN, pending);
        log::warn!("{pending} events arrived after the stop and are counted as SHUTDOWN drops");
    }
    seen.account(&source.stats(), &mut sorter);
    let final_report = sorter.report();
    for o in sinks.iter_mut() {
        if o.reports && o.sink.send_report(&final_report).is_ok() {
            reports_sent += 1;
        }
    }
    let decisions_discarded = sinks
        .iter()
        .map(|o| o.sink.stats().decisions_discarded)
        .sum();
    // Every tap is finished, also after one failed; the first failure is the run's.
    let record_dropped = taps.iter().map(|t| t.refused()).sum();
    let mut done = TapResults::default();
    let mut first_error = None;
    for t in taps {
        if let Err(e) = t.finish(&sorter, &final_report, record_dropped, &mut done) {
            first_error.get_or_insert(e);
        }
    }
    if let Some(e) = first_error {
        return Err(e);
    }
    let TapResults {
        record,
        recovered,
        state_writes,
    } = done;
    Ok(ServeSummary {
        counters: sorter.counters().clone(),
        final_report,
        decisions_unsent,
        reports_sent,
        model: sorter.model(),
        elapsed: started.elapsed(),
        record_dropped,
        record,
        recovered,
        resumed,
        state_writes,
        decisions_discarded,
        dead_nodes_cleaned: peers.dead_nodes_cleaned,
        publishers_lost: peers.publishers_lost,
        realtime,
    })
}

/// Says on stderr, once at start, which measurement values the scene config overrides
/// (they replace whatever the acquisition announces) and which it fills in.
fn announce_rules(cfg: &SorterConfig) {
    let line = |o: &guvsort_core::measurement::Overrides| {
        toml::to_string(o)
            .unwrap_or_default()
            .trim()
            .replace('\n', ", ")
    };
    let (d, o) = (&cfg.measurement.defaults, &cfg.measurement.overrides);
    if *o != guvsort_core::measurement::Overrides::default() {
        log::info!(
            "measurement.overrides replace what the acquisition announces: {}",
            line(o)
        );
    }
    if *d != guvsort_core::measurement::Overrides::default() {
        log::info!(
            "measurement.defaults fill in what the acquisition leaves unknown: {}",
            line(d)
        );
    }
}

/// What the serve loop tells a tap (state file, recording, dashboard). Every call is
/// made in the loop's thread, after the step it reports on is done and published;
/// a tap never blocks the loop (it hands work to a thread of its own or drops and
/// counts) and does not allocate per event.
trait Tap {
    /// A measurement was accepted (its values resolved).
    fn on_measurement(&mut self, _info: &MeasurementInfo, _meas: &Measurement) {}
    /// An event was decided and its decision published.
    fn on_decision(&mut self, _ev: &ContourEvent, _d: &SortDecision, _f: Option<&Features>) {}
    /// A population report was made and published; `refused`: events the taps have
    /// refused so far (the recorder's, for the dashboard's counter).
    fn on_report(&mut self, _rep: &PopulationReport, _sorter: &Sorter, _refused: u64) {}
    /// Between batches of events.
    fn tick(&mut self, _sorter: &Sorter) {}
    /// Events this tap refused (a full queue): counted, never waited for.
    fn refused(&self) -> u64 {
        0
    }
    /// At shutdown, after the final report: the tap's last word, into `out`.
    ///
    /// # Errors
    /// The tap's work could not be completed (a state or recording write).
    fn finish(
        self: Box<Self>,
        sorter: &Sorter,
        final_report: &PopulationReport,
        refused: u64,
        out: &mut TapResults,
    ) -> Result<(), ServeError>;
}

/// What the taps leave for the [`ServeSummary`].
#[derive(Default)]
struct TapResults {
    record: Option<guvsort_io::record::RecordSummary>,
    recovered: Option<guvsort_io::record::RecordSummary>,
    state_writes: u64,
}

/// Restores the sorter from the state file at `path` if there is one.
fn resume(
    path: &Path,
    sorter: &mut Sorter,
    have_prior: bool,
) -> Result<Option<Resumed>, StateError> {
    let stale = persist::remove_stale_temps(path);
    if stale > 0 {
        log::info!("removed {stale} temp file(s) of a state write that was interrupted (the state file is whole: writes are atomic)");
    }
    match std::fs::metadata(path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            log::info!("no state at {} yet: starting afresh (it is written every so often and at shutdown)", path.display());
            return Ok(None);
        }
        Err(source) => {
            return Err(StateError::Io {
                path: path.to_path_buf(),
                source,
            })
        }
        Ok(_) => {}
    }
    let st = persist::read(path)?;
    let line = st.summary();
    let (events_learned, events_in) = (st.events_learned(), st.counters.events_in);
    sorter.restore(st).map_err(|source| StateError::Invalid {
        path: path.to_path_buf(),
        source,
    })?;
    log::info!("resumed from {}: {line}", path.display());
    if have_prior {
        log::info!("the prior model is ignored: the state's model continues");
    }
    Ok(Some(Resumed {
        path: path.to_path_buf(),
        events_learned,
        events_in,
        warmed_up: sorter.warmed_up(),
    }))
}

/// The periodic persist: snapshots in the serve loop, written by a thread of its own.
struct StateTap {
    path: std::path::PathBuf,
    interval: Duration,
    last: Instant,
    /// `events_in` of the last snapshot handed over (nothing new: no write).
    last_events_in: Option<u64>,
    tx: crossbeam_channel::Sender<SorterState>,
    writer: std::thread::JoinHandle<(u64, Result<(), StateError>)>,
}

impl StateTap {
    fn start(path: &Path, interval_s: f64) -> StateTap {
        let (tx, rx) = crossbeam_channel::bounded::<SorterState>(1);
        let (path, at) = (path.to_path_buf(), path.to_path_buf());
        let writer = std::thread::Builder::new()
            .name("guvsort-state".into())
            .spawn(move || {
                let (mut writes, mut last) = (0u64, Ok(()));
                for st in rx {
                    last = persist::write(&path, &st);
                    match &last {
                        Ok(()) => writes += 1,
                        Err(e) => log::warn!("{e} — the previous state file stays"),
                    }
                }
                (writes, last)
            })
            .expect("spawn the state writer thread");
        StateTap {
            path: at,
            interval: Duration::from_secs_f64(interval_s),
            last: Instant::now(),
            last_events_in: None,
            tx,
            writer,
        }
    }

    /// Between batches: a snapshot for the writer when the interval is over, events
    /// came since the last one and the writer is free (never blocks).
    fn tick(&mut self, sorter: &Sorter) {
        if self.last.elapsed() < self.interval || self.tx.is_full() {
            return;
        }
        self.last = Instant::now();
        let n = sorter.counters().events_in;
        if self.last_events_in == Some(n) {
            return;
        }
        if self.tx.try_send(sorter.snapshot()).is_ok() {
            self.last_events_in = Some(n);
        }
    }

    /// At shutdown: the final state, written and waited for. Returns the writes.
    fn write_last(self, sorter: &Sorter) -> Result<u64, StateError> {
        let _ = self.tx.send(sorter.snapshot());
        drop(self.tx);
        let path = self.path;
        let (writes, last) = self.writer.join().unwrap_or_else(|_| {
            (
                0,
                Err(StateError::Io {
                    path,
                    source: std::io::Error::other("the state writer thread panicked"),
                }),
            )
        });
        last.map(|()| writes)
    }
}

impl Tap for StateTap {
    fn tick(&mut self, sorter: &Sorter) {
        StateTap::tick(self, sorter);
    }
    fn finish(
        self: Box<Self>,
        sorter: &Sorter,
        _: &PopulationReport,
        _: u64,
        out: &mut TapResults,
    ) -> Result<(), ServeError> {
        out.state_writes = self.write_last(sorter).map_err(ServeError::Persist)?;
        Ok(())
    }
}

/// The recorder as the serve loop feeds it: created on the first accepted measurement.
struct RecordTap {
    path: Option<std::path::PathBuf>,
    cfg: crate::config::RecordSection,
    instrument: String,
    config_text: String,
    recorder: Option<(Recorder, RecordSender)>,
    /// Acquisition timestamp of the first recorded event (the file's `time` origin).
    t0_ns: Option<u64>,
    recovered: Option<guvsort_io::record::RecordSummary>,
    /// The recorder could not be started: said once on stderr, then not retried.
    failed: bool,
}

impl RecordTap {
    fn new(cfg: &SorterConfig, config_text: String) -> RecordTap {
        RecordTap {
            path: cfg.record.path.clone(),
            cfg: cfg.record.clone(),
            instrument: cfg.instrument.clone(),
            config_text,
            recorder: None,
            t0_ns: None,
            recovered: None,
            failed: false,
        }
    }

    /// At start: segments of an earlier recording at the path that did not finish are
    /// merged by `recover` and the result moved aside, before this run records there;
    /// a finished recording already at the path (an earlier run's, restarted with the
    /// same `--record`) is moved aside too, so that this run's does not replace it.
    fn recover_leftovers(&mut self) -> Result<(), RecordError> {
        let Some(path) = self.path.clone() else {
            return Ok(());
        };
        let move_aside = |kind: &str| {
            let aside = aside_name(&path, kind);
            std::fs::rename(&path, &aside).map_err(|source| RecordError::Os {
                path: aside.clone(),
                source,
            })?;
            Ok::<_, RecordError>(aside)
        };
        if !record::segments(&path)?.is_empty() {
            let r = record::recover(&path)?;
            let aside = move_aside("recovered")?;
            log::info!("recovered {} events in {} segments of an earlier recording that did not finish into {} (this run records to {})", r.events, r.segments, aside.display(), path.display());
            self.recovered = Some(guvsort_io::record::RecordSummary { path: aside, ..r });
        } else if path.is_file() {
            let aside = move_aside("previous")?;
            log::info!(
                "{} holds an earlier recording: moved to {} (this run records to {})",
                path.display(),
                aside.display(),
                path.display()
            );
        }
        Ok(())
    }

    fn on_measurement(&mut self, info: &MeasurementInfo, meas: &Measurement) {
        let Some(path) = self.path.clone() else {
            return;
        };
        if self.recorder.is_some() || self.failed {
            return;
        }
        match self.start(&path, info, meas) {
            Ok(r) => {
                let tx = r.sender();
                self.recorder = Some((r, tx));
            }
            Err(e) => {
                self.failed = true;
                log::warn!(
                    "cannot record to {}: {e} — serving without recording",
                    path.display()
                );
            }
        }
    }

    fn start(
        &mut self,
        path: &Path,
        info: &MeasurementInfo,
        meas: &Measurement,
    ) -> Result<Recorder, RecordError> {
        let mut meta = WriteMeta::channel(
            &self.instrument,
            meas.pixel_size_um,
            meas.channel_width_um,
            meas.flow_rate_ul_s,
            medium_name(info),
            meas.temperature_c.unwrap_or(f64::NAN),
        );
        if info.roi_width > 0 && info.roi_height > 0 {
            meta.roi_size_x = u32::from(info.roi_width);
            meta.roi_size_y = u32::from(info.roi_height);
        }
        let (date, time) = utc_now();
        meta.date = date;
        meta.time = time;
        meta.run_index = i64::from(info.measurement_id);
        meta.user.push((
            "guvsort viscosity mPa s".into(),
            format!("{}", meas.viscosity_mpa_s),
        ));
        meta.user.push((
            "guvsort measurement id".into(),
            info.measurement_id.to_string(),
        ));
        let mut rc = RecorderConfig::new(path, meta, self.config_text.clone());
        rc.flush_every_events = self.cfg.flush_every_events.max(1);
        rc.flush_every = Duration::from_millis(self.cfg.flush_every_ms.max(1));
        Recorder::start(rc)
    }

    /// Offers one decided event; never blocks (a refusal is counted by the recorder).
    #[inline]
    fn record(&mut self, ev: &ContourEvent, d: &SortDecision, f: Option<&Features>) {
        let Some((_, tx)) = &self.recorder else {
            return;
        };
        let t0 = *self.t0_ns.get_or_insert(ev.timestamp_ns);
        let features = EventFeatures {
            shape: f.copied().unwrap_or(Features::NAN),
            frame: ev.frame,
            time_s: ev.timestamp_ns.saturating_sub(t0) as f64 * 1e-9,
        };
        let _ = tx.try_record_u16(
            &EventRecord {
                features,
                decision: *d,
            },
            ev.points(),
        );
    }

    fn dropped(&self) -> u64 {
        self.recorder
            .as_ref()
            .map_or(0, |(_, tx)| tx.stats().dropped)
    }
}

impl Tap for RecordTap {
    fn on_measurement(&mut self, info: &MeasurementInfo, meas: &Measurement) {
        RecordTap::on_measurement(self, info, meas);
    }
    #[inline]
    fn on_decision(&mut self, ev: &ContourEvent, d: &SortDecision, f: Option<&Features>) {
        self.record(ev, d, f);
    }
    fn refused(&self) -> u64 {
        self.dropped()
    }
    fn finish(
        mut self: Box<Self>,
        _: &Sorter,
        report: &PopulationReport,
        _: u64,
        out: &mut TapResults,
    ) -> Result<(), ServeError> {
        out.recovered = self.recovered.take();
        if let Some((r, tx)) = self.recorder.take() {
            drop(tx);
            out.record = Some(r.finish(Some(report))?);
        }
        Ok(())
    }
}

/// `<stem>.<kind>-<n>.rtdc` beside `path`, the first that does not exist.
fn aside_name(path: &Path, kind: &str) -> std::path::PathBuf {
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    (1..)
        .map(|n| dir.join(format!("{stem}.{kind}-{n}.rtdc")))
        .find(|p| !p.exists())
        .expect("a free name")
}

/// The recording's `setup:medium`: the wire code's dclab name, `other` for none.
fn medium_name(info: &MeasurementInfo) -> &'static str {
    info.medium()
        .and_then(guvsort_proto::MediumCode::dclab_name)
        .unwrap_or("other")
}

/// Today's date and time, UTC, as `YYYY-MM-DD` and `HH:MM:SS` (the `.rtdc`
/// attributes `experiment:date` and `experiment:time`).
fn utc_now() -> (String, String) {
    utc_date_time(std::time::SystemTime::now())
}

fn utc_date_time(t: std::time::SystemTime) -> (String, String) {
    // RFC 3339 at whole seconds: `YYYY-MM-DDTHH:MM:SSZ`.
    let s = humantime::format_rfc3339_seconds(t).to_string();
    let (date, time) = s.split_once('T').unwrap_or((&s, ""));
    (date.to_string(), time.trim_end_matches('Z').to_string())
}

/// The in-process dashboard: its server, feed and the decision batcher.
#[cfg(feature = "dashboard")]
struct DashTap {
    server: Option<crate::dashboard::DashboardServer>,
    tx: crate::dashboard::DashboardSender,
    batcher: crate::dashboard::EventBatcher,
    instrument: String,
    /// Decision latency since the previous report, µs (recording does not allocate).
    latency_us: hdrhistogram::Histogram<u64>,
}

#[cfg(feature = "dashboard")]
impl DashTap {
    fn start(
        cfg: &SorterConfig,
        tell: Option<&crossbeam_channel::Sender<std::net::SocketAddr>>,
    ) -> Result<Option<DashTap>, ServeError> {
        use crate::dashboard::{dashboard_channel, DashboardConfig, DashboardServer, EventBatcher};
        let Some(http) = &cfg.dashboard.http else {
            return Ok(None);
        };
        let addr: std::net::SocketAddr = http
            .parse()
            .map_err(|e| ServeError::Dashboard(format!("dashboard.http = {http:?}: {e}")))?;
        let (tx, feed) = dashboard_channel(256);
        let dc = DashboardConfig {
            addr,
            title: format!("guvsort {}", cfg.instrument),
            ..DashboardConfig::default()
        };
        let server =
            DashboardServer::start(dc, feed).map_err(|e| ServeError::Dashboard(e.to_string()))?;
        let at = server.local_addr();
        log::info!("dashboard on http://{at}/");
        if let Some(w) = crate::dashboard::exposure_warning(at) {
            log::warn!("{w}");
        }
        if let Some(t) = tell {
            let _ = t.send(at);
        }
        Ok(Some(DashTap {
            server: Some(server),
            tx,
            batcher: EventBatcher::new(cfg.instrument.clone(), cfg.dashboard.events_every, 32),
            instrument: cfg.instrument.clone(),
            latency_us: hdrhistogram::Histogram::new_with_bounds(1, 60_000_000, 3)
                .expect("valid histogram bounds"),
        }))
    }

    #[inline]
    fn on_decision(&mut self, d: &SortDecision) {
        if d.recv_ns != 0 && d.send_ns >= d.recv_ns {
            let _ = self
                .latency_us
                .record(((d.send_ns - d.recv_ns) / 1000).max(1));
        }
        if let Some(u) = self.batcher.push(d) {
            let _ = self.tx.try_send(u);
        }
    }

    fn on_report(&mut self, rep: &PopulationReport, sorter: &Sorter, record_dropped: u64) {
        use crate::dashboard::{ClassFit, DashboardReport, DashboardUpdate};
        if let Some(u) = self.batcher.flush() {
            let _ = self.tx.try_send(u);
        }
        let fits: Vec<ClassFit> = sorter
            .class_lines()
            .into_iter()
            .map(|l| ClassFit {
                slope_per_um2: l.map(|l| l.0),
                intercept: l.map(|l| l.1),
            })
            .collect();
        let h = &self.latency_us;
        let lat = if h.is_empty() {
            (None, None)
        } else {
            (
                Some(h.value_at_quantile(0.5) as f64),
                Some(h.value_at_quantile(0.999) as f64),
            )
        };
        self.latency_us.reset();
        let l = sorter
            .current_measurement()
            .map_or(f64::NAN, |m| m.channel_width_um);
        let target = sorter
            .config()
            .policy
            .target_class(rep.n_classes as usize)
            .and_then(|c| u8::try_from(c).ok());
        // The live model is always of the configured kind (warm-up, updates and refit
        // all use it); the page labels the histogram's curves with it.
        let report = DashboardReport::from_report(rep, l, &fits, lat, record_dropped, target)
            .with_mixture_model(sorter.config().mixture.model);
        let _ = self.tx.try_send(DashboardUpdate::Report {
            instrument: self.instrument.clone(),
            report,
        });
    }

    fn stop(&mut self) {
        if let Some(s) = self.server.take() {
            // Let the last updates reach the page before it goes.
            std::thread::sleep(Duration::from_millis(300));
            if let Err(e) = s.stop() {
                log::warn!("{e}");
            }
        }
    }
}

#[cfg(feature = "dashboard")]
impl Tap for DashTap {
    #[inline]
    fn on_decision(&mut self, _: &ContourEvent, d: &SortDecision, _: Option<&Features>) {
        DashTap::on_decision(self, d);
    }
    fn on_report(&mut self, rep: &PopulationReport, sorter: &Sorter, refused: u64) {
        DashTap::on_report(self, rep, sorter, refused);
    }
    fn finish(
        mut self: Box<Self>,
        sorter: &Sorter,
        report: &PopulationReport,
        refused: u64,
        _: &mut TapResults,
    ) -> Result<(), ServeError> {
        DashTap::on_report(&mut self, report, sorter, refused);
        self.stop();
        Ok(())
    }
}

/// Transport loss counters already accounted to the sorter.
#[derive(Default)]
struct LossSeen {
    gaps: u64,
    queue_full: u64,
    malformed: u64,
}

impl LossSeen {
    /// Counts what the transport lost since the last call as received and dropped.
    fn account(&mut self, st: &guvsort_transport::SourceStats, sorter: &mut Sorter) {
        for (now, before, reason) in [
            (st.sequence_gaps, &mut self.gaps, DropReason::SEQUENCE_GAP),
            (st.queue_full, &mut self.queue_full, DropReason::QUEUE_FULL),
            (st.malformed, &mut self.malformed, DropReason::MALFORMED),
        ] {
            if now > *before {
                sorter.count_drop(reason, now - *before);
                *before = now;
            }
        }
    }
}

/// One line summarising a report, for logs.
pub fn report_line(r: &PopulationReport) -> String {
    let mut s = format!("report {}: {} events", r.report_index, r.events_in);
    for (i, c) in r.classes().iter().enumerate() {
        let k = c
            .running_k()
            .map_or_else(|| "– (none yet)".into(), |k| format!("{k:.3} N/m"));
        s.push_str(&format!("; class {i}: n {} w {:.2} K {k}", c.n, c.weight));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::utc_date_time;
    use std::time::{Duration, UNIX_EPOCH};

    /// A finished recording at the path is moved aside at start, to the first free
    /// `<stem>.previous-<n>.rtdc`, its bytes kept; no file at the path, nothing moved.
    #[test]
    fn an_earlier_recording_at_the_path_is_moved_aside() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run1.rtdc");
        let mut cfg = crate::SorterConfig::default();
        cfg.record.path = Some(path.clone());
        let mut tap = super::RecordTap::new(&cfg, String::new());
        tap.recover_leftovers().unwrap();
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
        for (n, bytes) in [(1, "first run"), (2, "second run")] {
            std::fs::write(&path, bytes).unwrap();
            tap.recover_leftovers().unwrap();
            assert!(!path.exists());
            let aside = dir.path().join(format!("run1.previous-{n}.rtdc"));
            assert_eq!(std::fs::read_to_string(&aside).unwrap(), bytes);
        }
        assert!(tap.recovered.is_none());
    }

    /// Known instants (seconds since the epoch, from `date -u -d @N`): the epoch, a
    /// leap day, the last second of a century year that is a leap year.
    #[test]
    fn utc_date_and_time_of_known_instants() {
        for (secs, date, time) in [
            (0, "1970-01-01", "00:00:00"),
            (951_782_400, "2000-02-29", "00:00:00"),
            (978_307_199, "2000-12-31", "23:59:59"),
            (1_797_464_191, "2026-12-16", "23:36:31"),
        ] {
            let t = UNIX_EPOCH + Duration::from_secs(secs);
            assert_eq!(
                utc_date_time(t),
                (date.to_string(), time.to_string()),
                "{secs}"
            );
        }
    }
}
