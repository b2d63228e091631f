//! The other ends of the sort path: a **replayer** that publishes a measurement's
//! contours as acquisition software would and collects the decisions (latency,
//! completeness), the decision, report and status streams a [`gate`](crate::gate),
//! monitor or acquisition program reads.
//!
//! They work over iceoryx2 or zenoh through [`Feeder`] and [`DecisionStream`], which
//! wrap the transport's client ports.
//!
//! # Replay pacing and flow control
//! With a rate, event *i* is sent at `t₀ + i/rate`, with its acquisition timestamp
//! taken at the send; between sends the replayer spins polling for decisions (one core
//! busy), so pacing jitter and latency resolution stay in the microseconds. With `max`, events are sent as fast as the sorter answers, with at most
//! `window` events in flight — the highest rate the sorter sustains without loss.
//!
//! Latency is measured at the replayer: from just before `publish_event` to the receipt
//! of that event's decision, on `CLOCK_MONOTONIC`, into an HDR histogram (µs, 3
//! significant digits).

use crate::monotonic_ns;
use guvsort_core::geometry::Point;
use guvsort_core::measurement::RawMeta;
use guvsort_proto::{
    ContourEvent, MeasurementInfo, MeasurementStatus, PopulationReport, ReasonCode, SortDecision,
};
use guvsort_transport::{EventFeed, ServiceNames, Subscriber, TransportError};
use hdrhistogram::Histogram;
use std::time::{Duration, Instant};

/// Which transport a client uses.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ClientTransport {
    Iceoryx2,
    /// zenoh peer with these endpoints (e.g. connect to the sorter's listen endpoint,
    /// or to a lab router), with its certificates and credentials (none: empty).
    Zenoh {
        listen: Vec<String>,
        connect: Vec<String>,
        security: guvsort_transport::ZenohSecurity,
        /// Peer, or client of one router (behind a lab router).
        mode: guvsort_transport::ZenohMode,
    },
}

/// Publishes measurement info and events, over whichever transport the [`Client`]
/// opened ([`EventFeed`]; boxed: the publishers are large and of very different
/// sizes — iceoryx2's about 1.7 kB, zenoh's about 0.5 kB). Like the iceoryx2 ports,
/// the client's ports stay on the thread that opened them (not `Send`).
pub struct Feeder(Box<dyn EventFeed>);

/// Receives decisions ([`Subscriber`] of either transport).
pub struct DecisionStream(Box<dyn Subscriber<SortDecision>>);

/// Receives population reports.
pub struct ReportStream(Box<dyn Subscriber<PopulationReport>>);

/// Receives the sorter's [`MeasurementStatus`] answers.
pub struct StatusStream(Box<dyn Subscriber<MeasurementStatus>>);

impl StatusStream {
    /// Waits up to `timeout` for statuses, then hands them to `f`.
    ///
    /// # Errors
    /// The transport failed.
    pub fn wait(
        &mut self,
        timeout: Duration,
        mut f: impl FnMut(&MeasurementStatus),
    ) -> Result<usize, TransportError> {
        self.0.wait(timeout, &mut f)
    }

    /// Waits up to `timeout` for the status of `measurement_id` (the last one if several
    /// came); `None` if none came.
    ///
    /// # Errors
    /// The transport failed.
    pub fn status_of(
        &mut self,
        measurement_id: u32,
        timeout: Duration,
    ) -> Result<Option<MeasurementStatus>, TransportError> {
        let deadline = Instant::now() + timeout;
        let mut found = None;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            self.wait(left.min(Duration::from_millis(20)), |st| {
                if st.measurement_id == measurement_id {
                    found = Some(*st);
                }
            })?;
            if found.is_some() || left.is_zero() {
                return Ok(found);
            }
        }
    }
}

/// One line saying what the sorter answered to a measurement, e.g.
/// `measurement 1: ACCEPTED — accepted: viscosity 4.7130 mPa*s`.
pub fn status_line(st: &MeasurementStatus) -> String {
    let state = st
        .state()
        .map_or_else(|| format!("state {}", st.state), |s| s.name().to_owned());
    let field = match st.field() {
        Some(guvsort_proto::MeasurementField::NONE) => String::new(),
        Some(f) => format!(" (field {f})"),
        None => format!(" (field code {})", st.field),
    };
    format!(
        "measurement {}: {state}{field} — {}",
        st.measurement_id,
        st.message()
    )
}

impl ReportStream {
    /// Waits up to `timeout` for reports, then hands them to `f`.
    ///
    /// # Errors
    /// The transport failed.
    pub fn wait(
        &mut self,
        timeout: Duration,
        mut f: impl FnMut(&PopulationReport),
    ) -> Result<usize, TransportError> {
        self.0.wait(timeout, &mut f)
    }
}

/// An open client connection: one feeder and/or one decision stream.
pub struct Client {
    #[cfg(feature = "zenoh")]
    session: Option<guvsort_transport::zenoh::Session>,
    transport: ClientTransport,
    names: ServiceNames,
}

fn not_built(what: &str) -> TransportError {
    TransportError::Config(format!(
        "transport {what} is not built into this binary (cargo feature {what:?})"
    ))
}

impl Client {
    /// The zenoh session of a zenoh client (to declare more on the same endpoints).
    #[cfg(feature = "zenoh")]
    pub fn zenoh_session(&self) -> Option<&guvsort_transport::zenoh::Session> {
        self.session.as_ref()
    }

    /// Prepares a client for `names` over `transport` (zenoh: opens the session).
    ///
    /// # Errors
    /// The transport cannot be set up, or is not built in.
    pub fn open(transport: ClientTransport, names: ServiceNames) -> Result<Client, TransportError> {
        match &transport {
            ClientTransport::Iceoryx2 => {
                if cfg!(not(feature = "iceoryx2")) {
                    return Err(not_built("iceoryx2"));
                }
                Ok(Client {
                    #[cfg(feature = "zenoh")]
                    session: None,
                    transport,
                    names,
                })
            }
            #[cfg(feature = "zenoh")]
            ClientTransport::Zenoh {
                listen,
                connect,
                security,
                mode,
            } => {
                let sc = guvsort_transport::zenoh::SessionConfig {
                    listen: listen.clone(),
                    connect: connect.clone(),
                    security: security.clone(),
                    mode: *mode,
                };
                let session = guvsort_transport::zenoh::Session::open(&names, &sc)?;
                Ok(Client {
                    session: Some(session),
                    transport,
                    names,
                })
            }
            #[cfg(not(feature = "zenoh"))]
            ClientTransport::Zenoh { .. } => Err(not_built("zenoh")),
        }
    }

    /// A feeder of events. `block`: wait for a congested link rather than drop (zenoh).
    ///
    /// # Errors
    /// The transport refuses the publisher (e.g. incompatible payload types).
    pub fn feeder(&self, block: bool) -> Result<Feeder, TransportError> {
        let _ = block;
        match &self.transport {
            #[cfg(feature = "iceoryx2")]
            ClientTransport::Iceoryx2 => Ok(Feeder(Box::new(
                guvsort_transport::iceoryx2::EventPublisher::new(&self.names)?,
            ))),
            #[cfg(feature = "zenoh")]
            ClientTransport::Zenoh { .. } => Ok(Feeder(Box::new(
                guvsort_transport::zenoh::EventPublisher::new(
                    self.session.as_ref().expect("zenoh session"),
                    block,
                )?,
            ))),
            #[allow(unreachable_patterns)]
            _ => Err(not_built("transport")),
        }
    }

    /// A subscriber of decisions.
    ///
    /// # Errors
    /// The transport refuses the subscriber.
    pub fn decisions(&self) -> Result<DecisionStream, TransportError> {
        match &self.transport {
            #[cfg(feature = "iceoryx2")]
            ClientTransport::Iceoryx2 => Ok(DecisionStream(Box::new(
                guvsort_transport::iceoryx2::DecisionSubscriber::new(&self.names)?,
            ))),
            #[cfg(feature = "zenoh")]
            ClientTransport::Zenoh { .. } => Ok(DecisionStream(Box::new(
                guvsort_transport::zenoh::DecisionSubscriber::new(
                    self.session.as_ref().expect("zenoh session"),
                    1 << 16,
                )?,
            ))),
            #[allow(unreachable_patterns)]
            _ => Err(not_built("transport")),
        }
    }
}

impl Client {
    /// A subscriber of the sorter's measurement statuses. Open it before the measurement
    /// is published.
    ///
    /// # Errors
    /// The transport refuses the subscriber.
    pub fn statuses(&self) -> Result<StatusStream, TransportError> {
        match &self.transport {
            #[cfg(feature = "iceoryx2")]
            ClientTransport::Iceoryx2 => Ok(StatusStream(Box::new(
                guvsort_transport::iceoryx2::StatusSubscriber::new(&self.names)?,
            ))),
            #[cfg(feature = "zenoh")]
            ClientTransport::Zenoh { .. } => Ok(StatusStream(Box::new(
                guvsort_transport::zenoh::StatusSubscriber::new(
                    self.session.as_ref().expect("zenoh session"),
                    64,
                )?,
            ))),
            #[allow(unreachable_patterns)]
            _ => Err(not_built("transport")),
        }
    }

    /// A subscriber of population reports.
    ///
    /// # Errors
    /// The transport refuses the subscriber.
    pub fn reports(&self) -> Result<ReportStream, TransportError> {
        match &self.transport {
            #[cfg(feature = "iceoryx2")]
            ClientTransport::Iceoryx2 => Ok(ReportStream(Box::new(
                guvsort_transport::iceoryx2::ReportSubscriber::new(&self.names)?,
            ))),
            #[cfg(feature = "zenoh")]
            ClientTransport::Zenoh { .. } => Ok(ReportStream(Box::new(
                guvsort_transport::zenoh::ReportSubscriber::new(
                    self.session.as_ref().expect("zenoh session"),
                    256,
                )?,
            ))),
            #[allow(unreachable_patterns)]
            _ => Err(not_built("transport")),
        }
    }
}

impl Feeder {
    /// # Errors
    /// The transport failed.
    pub fn publish_measurement(&mut self, m: &MeasurementInfo) -> Result<(), TransportError> {
        self.0.publish_measurement(m)
    }

    /// # Errors
    /// The transport failed.
    pub fn publish_event(&mut self, e: &ContourEvent) -> Result<(), TransportError> {
        self.0.publish_event(e)
    }

    /// Waits until a sorter subscribes to the events.
    ///
    /// # Errors
    /// [`TransportError::Timeout`] when none came within `timeout`.
    pub fn wait_for_sorter(&self, timeout: Duration) -> Result<(), TransportError> {
        self.0.wait_for_sorter(timeout)
    }

    /// zenoh: events at the full fixed size instead of trimmed (no effect on iceoryx2).
    pub fn set_full_payload(&mut self, full: bool) {
        self.0.set_full_payload(full);
    }
}

impl DecisionStream {
    /// Hands every decision that has arrived to `f`.
    ///
    /// # Errors
    /// The transport failed.
    pub fn poll(&mut self, mut f: impl FnMut(&SortDecision)) -> Result<usize, TransportError> {
        self.0.poll(&mut f)
    }

    /// Waits up to `timeout` for decisions, then hands them to `f`.
    ///
    /// # Errors
    /// The transport failed.
    pub fn wait(
        &mut self,
        timeout: Duration,
        mut f: impl FnMut(&SortDecision),
    ) -> Result<usize, TransportError> {
        self.0.wait(timeout, &mut f)
    }

    /// The transport's port, as the [`gate`](crate::gate) reads it.
    pub fn subscriber(&mut self) -> &mut dyn Subscriber<SortDecision> {
        &mut *self.0
    }
}

pub use guvsort_core::wire::{fill_event, measurement_info};

/// How a replay is paced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Rate {
    /// Events per second.
    Hz(f64),
    /// As fast as the sorter answers, with at most this many events in flight.
    Max { window: usize },
}

/// Options of [`replay`].
#[derive(Debug, Clone)]
pub struct ReplayOptions {
    pub rate: Rate,
    pub loops: usize,
    pub measurement_id: u32,
    /// How long to wait for outstanding decisions at the end.
    pub drain_timeout: Duration,
}

/// What a replay saw.
#[derive(Debug, Clone)]
pub struct ReplayStats {
    pub sent: u64,
    pub decisions: u64,
    /// Events without a decision when the replay ended.
    pub missing: u64,
    /// Decisions for an index that already had one (must stay 0).
    pub duplicates: u64,
    /// Decisions for an index this replay never sent.
    pub unexpected: u64,
    pub by_reason: [u64; guvsort_proto::MAX_REASONS],
    pub by_verdict: [u64; 3],
    /// Send → decision, µs.
    pub latency_us: Histogram<u64>,
    /// The decision per event index (`None` if missing).
    pub per_event: Vec<Option<SortDecision>>,
    pub elapsed: Duration,
}

impl ReplayStats {
    /// Achieved event rate, events/s.
    pub fn rate(&self) -> f64 {
        self.sent as f64 / self.elapsed.as_secs_f64().max(1e-9)
    }
}

/// Publishes `contours` (event i has index `loop·n + i`) after `info`, and collects one
/// decision per event.
///
/// # Errors
/// A transport failure while publishing or receiving.
pub fn replay(
    contours: &[Vec<Point>],
    info: &MeasurementInfo,
    feeder: &mut Feeder,
    decisions: &mut DecisionStream,
    opts: &ReplayOptions,
) -> Result<ReplayStats, TransportError> {
    let n = contours.len();
    let total = n * opts.loops.max(1);
    let mut st = ReplayStats {
        sent: 0,
        decisions: 0,
        missing: 0,
        duplicates: 0,
        unexpected: 0,
        by_reason: [0; guvsort_proto::MAX_REASONS],
        by_verdict: [0; 3],
        latency_us: Histogram::new_with_bounds(1, 60_000_000, 3).expect("valid histogram bounds"),
        per_event: vec![None; total],
        elapsed: Duration::ZERO,
    };
    let mut sent_at = vec![0u64; total];
    feeder.publish_measurement(info)?;
    let mut ev = Box::new(ContourEvent::new(opts.measurement_id, 0, 0, 0));
    let start = Instant::now();
    let mid = opts.measurement_id;
    let on_decision = |d: &SortDecision, st: &mut ReplayStats, sent_at: &[u64]| {
        let now = monotonic_ns();
        let i = d.event_index as usize;
        if d.measurement_id != mid || i >= total || sent_at[i] == 0 {
            st.unexpected += 1;
            return;
        }
        if st.per_event[i].is_some() {
            st.duplicates += 1;
            return;
        }
        st.per_event[i] = Some(*d);
        st.decisions += 1;
        st.by_reason[(d.reason as usize).min(guvsort_proto::MAX_REASONS - 1)] += 1;
        st.by_verdict[(d.verdict as usize).min(2)] += 1;
        let _ = st
            .latency_us
            .record(((now.saturating_sub(sent_at[i])) / 1000).max(1));
    };
    let mut frame = 0u64;
    for idx in 0..total {
        let c = &contours[idx % n];
        match opts.rate {
            Rate::Hz(hz) => {
                // Poll for decisions while waiting for the send time: the latency is
                // then measured to within a poll, not to within the send period.
                let t = start + Duration::from_secs_f64(idx as f64 / hz);
                while Instant::now() < t {
                    if decisions.poll(|d| on_decision(d, &mut st, &sent_at))? == 0 {
                        std::hint::spin_loop();
                    }
                }
            }
            Rate::Max { window } => {
                // Keep at most `window` events in flight.
                let deadline = Instant::now() + Duration::from_secs(5);
                while st.sent - st.decisions >= window as u64 && Instant::now() < deadline {
                    decisions.poll(|d| on_decision(d, &mut st, &sent_at))?;
                }
            }
        }
        frame += 1;
        ev.event_index = idx as u64;
        ev.frame = frame;
        fill_event(&mut ev, c);
        let t = monotonic_ns();
        ev.timestamp_ns = t;
        sent_at[idx] = t.max(1);
        feeder.publish_event(&ev)?;
        st.sent += 1;
        decisions.poll(|d| on_decision(d, &mut st, &sent_at))?;
    }
    let deadline = Instant::now() + opts.drain_timeout;
    while st.decisions < st.sent && Instant::now() < deadline {
        decisions.wait(Duration::from_millis(10), |d| {
            on_decision(d, &mut st, &sent_at)
        })?;
    }
    st.elapsed = start.elapsed();
    st.missing = st.sent - st.decisions;
    Ok(st)
}

/// Loads a measurement's contours (stored or traced from masks) for replay.
///
/// # Errors
/// The file cannot be read.
pub fn load_contours(
    path: &std::path::Path,
) -> Result<(RawMeta, Vec<Vec<Point>>), guvsort_io::IoError> {
    let mut f = guvsort_io::rtdc::RtdcFile::open(path)?;
    let mut out = Vec::with_capacity(f.len());
    for i in 0..f.len() {
        let mut c = Vec::new();
        f.contour(i, &mut c)?;
        out.push(c);
    }
    Ok((f.meta().clone(), out))
}

/// Counts by reason as `(name, count)` for every reason with a non-zero count.
pub fn reason_counts(by_reason: &[u64]) -> Vec<(&'static str, u64)> {
    ReasonCode::ALL
        .iter()
        .filter_map(|r| {
            let c = by_reason[r.code() as usize];
            (c > 0).then(|| (r.name(), c))
        })
        .collect()
}
