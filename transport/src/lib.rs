//! Moving wire messages between processes: contour events and measurement info in,
//! sort decisions and population reports out — over iceoryx2 (shared memory, same host)
//! or zenoh (TCP, same host or network).
//!
//! This is the only module that knows iceoryx2 or zenoh; the rest of guvsort sees the
//! [`proto`](guvsort_proto) types and the traits here. The byte layouts themselves are
//! defined only in `guvsort-proto`.
//!
//! # Which part to use
//!
//! * The **sorter** reads through an [`EventSource`] and writes through a
//!   [`DecisionSink`]: [`iceoryx2::Source`] / [`iceoryx2::Sink`] (feature `iceoryx2`) or
//!   [`zenoh::Source`] / [`zenoh::Sink`] (feature `zenoh`).
//! * **Clients** use the other direction of the same services: replay (or an acquisition
//!   simulator) an `EventPublisher`, a sort gate a `DecisionSubscriber`, a monitor a
//!   `ReportSubscriber` — one of each per transport module.
//! * Names: [`ServiceNames`] turns a prefix and an instrument id into the four service
//!   names / key expressions `<prefix>/<instrument>/{events,measurements,decisions,population}`.
//!
//! The hot path never copies an event needlessly: [`EventSource::poll`] hands a
//! reference into the received sample ([`Incoming::Event`]) to a callback; with iceoryx2
//! that reference points straight into shared memory, with zenoh into one decode buffer
//! owned by the source.
//!
//! # Behaviour you will run into
//!
//! **Late subscribers.** Events and decisions have no history: a sorter (or gate) that
//! starts late sees only what is published after it connected. Measurement info and
//! population reports keep the last value for late subscribers on iceoryx2 (history 1);
//! zenoh keeps nothing, so a zenoh publisher must publish the measurement after
//! its peer is connected (`EventPublisher::wait_for_subscribers`). An event whose
//! measurement the sorter has not seen is answered `UNKNOWN_MEASUREMENT` by the sorter,
//! not dropped here.
//!
//! **Back-pressure.** Nothing here ever blocks the sorter. A sorter that falls behind
//! loses the *oldest* events (iceoryx2 safe overflow; zenoh: a full bounded queue drops
//! the newest arrivals) and the loss is counted ([`SourceStats`]: `sequence_gaps` from
//! gaps in `event_index`, `queue_full` for zenoh). A slow gate loses decisions for
//! itself only; the sorter counts them ([`SinkStats::decisions_discarded`]) and carries
//! on. Client-side event publishers (replay) may block instead, so that tests and replays
//! are complete.
//!
//! **Silence and disconnection.** [`EventSource::wait`] returns `Ok(0)` when nothing
//! arrived before its timeout — a silent feed is detected by the caller, not hidden.
//! A publisher that goes away is not an error on either transport: the source simply
//! stays silent. Stale iceoryx2 resources of crashed processes are removed when a node
//! is created, and by the sorter's periodic [`EventSource::maintain`] (so that a
//! SIGKILLed replayer or gate stops counting as connected within a second, and a
//! killed gate's full buffer stops costing discarded decisions).
//!
//! **Malformed input.** The transports check only what they must to build a value (the
//! byte length on zenoh); version and `n_points` are left to the sorter, which answers
//! `REJECT_VERSION` / `REJECT_TOO_MANY_POINTS` (see `Wire::validate`). A mismatched
//! iceoryx2 *type name* (another protocol version) is refused when the port is created:
//! [`TransportError::IncompatibleTypes`].

use core::fmt;
use core::time::Duration;

use guvsort_proto::{
    ContourEvent, MeasurementInfo, MeasurementStatus, PopulationReport, SortDecision,
};

#[cfg(feature = "iceoryx2")]
pub mod iceoryx2;
#[cfg(all(feature = "iceoryx2", unix))]
pub mod shm_permissions;
#[cfg(feature = "zenoh")]
pub mod zenoh;

/// One received message, borrowed from the transport for the duration of a callback.
#[derive(Debug, Clone, Copy)]
pub enum Incoming<'a> {
    /// Measurement info (new or changed). Small; by value.
    Measurement(MeasurementInfo),
    /// One contour event, borrowed from the received sample (no copy). Not validated:
    /// call `Wire::validate` and answer with the matching reason code.
    Event(&'a ContourEvent),
}

/// Counters of an [`EventSource`]. Monotonic over the source's life.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SourceStats {
    /// Events handed to the callback.
    pub events: u64,
    /// Measurement infos handed to the callback.
    pub measurements: u64,
    /// Events missing according to gaps in `event_index` within one measurement
    /// (lost to overflow upstream, or never sent).
    pub sequence_gaps: u64,
    /// Messages dropped because the bounded queue to the hot loop was full (zenoh only).
    pub queue_full: u64,
    /// Payloads of the wrong length (zenoh only); not handed to the callback.
    pub malformed: u64,
    /// Calls of [`EventSource::wait`] that ended with nothing received.
    pub silent_timeouts: u64,
}

/// Counts events missing between consecutive indices of one measurement (shared by the
/// transports so that both count gaps the same way).
#[cfg_attr(not(any(feature = "iceoryx2", feature = "zenoh")), allow(dead_code))]
pub(crate) fn count_gap(stats: &mut SourceStats, last: &mut Option<(u32, u64)>, e: &ContourEvent) {
    if let Some((m, i)) = *last {
        if m == e.measurement_id && e.event_index > i.saturating_add(1) {
            stats.sequence_gaps += e.event_index - i - 1;
        }
    }
    *last = Some((e.measurement_id, e.event_index));
}

/// Counters of a [`DecisionSink`]. Monotonic over the sink's life.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SinkStats {
    /// Decisions handed to the transport.
    pub decisions_sent: u64,
    /// Decision copies discarded because a receiver's buffer was full (iceoryx2: counted
    /// per slow receiver that has received at least once — iceoryx2 drops for a receiver
    /// that never polled without telling; zenoh: not observable, stays 0, congestion
    /// drops happen inside zenoh).
    pub decisions_discarded: u64,
    /// Reports handed to the transport.
    pub reports_sent: u64,
}

/// Longest sleep of a busy-polling source told to yield
/// ([`EventSource::yield_while_idle`]): what a message from a publisher that does not
/// notify waits at most beyond its arrival. A notifying publisher (guvsort's, the Python
/// and C clients') wakes the source at once.
pub const YIELD_WAIT: Duration = Duration::from_micros(100);

/// Where the sorter's incoming messages come from.
pub trait EventSource {
    /// Hands every message that has arrived to `f`, without waiting; returns how many.
    ///
    /// # Errors
    ///
    /// [`TransportError::Receive`] if the transport failed (a broken connection or
    /// corrupted shared memory), not when there is simply nothing to receive.
    fn poll(&mut self, f: &mut dyn FnMut(Incoming<'_>)) -> Result<usize, TransportError>;

    /// Like [`poll`](Self::poll), but first waits up to `timeout` for something to
    /// arrive (busy-polling or sleeping, as the source was configured). `Ok(0)` means
    /// the feed was silent for the whole `timeout`.
    ///
    /// # Errors
    ///
    /// As [`poll`](Self::poll); also [`TransportError::Interrupted`] if a signal ended
    /// the wait.
    fn wait(
        &mut self,
        timeout: Duration,
        f: &mut dyn FnMut(Incoming<'_>),
    ) -> Result<usize, TransportError>;

    /// The counters so far.
    fn stats(&self) -> SourceStats;

    /// While `on`, a busy-polling source sleeps on its wake-up service between messages
    /// (each sleep ends at a publisher's notify, or after at most [`YIELD_WAIT`])
    /// instead of spinning: the serve loop sets it while a fit runs on a thread of its
    /// own, so that on a machine with as many busy threads as cores the fit does not
    /// take the sort path's core by preemption. A source that does not spin ignores it
    /// (the default).
    fn yield_while_idle(&mut self, on: bool) {
        let _ = on;
    }

    /// Housekeeping off the hot path (the serve loop calls it about twice a second,
    /// between batches of events): removes what crashed peers left behind and says how
    /// many event publishers are connected. May allocate. The default does nothing.
    fn maintain(&mut self) -> Maintenance {
        Maintenance::default()
    }
}

/// What one [`EventSource::maintain`] call found.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Maintenance {
    /// Dead peers (iceoryx2 nodes of processes that died without cleaning up, e.g. a
    /// SIGKILLed replayer or gate) whose resources this call removed.
    pub dead_nodes_cleaned: u64,
    /// Event publishers connected after the cleanup (`None`: the transport cannot tell).
    pub publishers: Option<usize>,
}

/// The clients' side of the events service: an acquisition program or a replayer
/// publishes a measurement and its events through it (`EventPublisher` of either
/// transport module). Client publishers may block instead of dropping, so that a
/// replay is complete.
pub trait EventFeed {
    /// Publishes the measurement's info (before its events).
    ///
    /// # Errors
    /// The transport failed.
    fn publish_measurement(&mut self, m: &MeasurementInfo) -> Result<(), TransportError>;
    /// Publishes one event.
    ///
    /// # Errors
    /// The transport failed.
    fn publish_event(&mut self, e: &ContourEvent) -> Result<(), TransportError>;
    /// Waits until a sorter subscribes to the events.
    ///
    /// # Errors
    /// [`TransportError::Timeout`] when none came within `timeout`.
    fn wait_for_sorter(&self, timeout: Duration) -> Result<(), TransportError>;
    /// zenoh: send every event at the full fixed size instead of trimmed to its points
    /// (for the bench's comparison); iceoryx2 always shares the whole sample.
    fn set_full_payload(&mut self, full: bool) {
        let _ = full;
    }
}

/// A client's subscription to one of the sorter's outputs: decisions (a sort gate),
/// population reports (a monitor) or measurement statuses (an acquisition program);
/// `Subscription<T>` of either transport module.
pub trait Subscriber<T> {
    /// Hands every message that has arrived to `f`; how many.
    ///
    /// # Errors
    /// The transport failed.
    fn poll(&mut self, f: &mut dyn FnMut(&T)) -> Result<usize, TransportError>;
    /// Like [`poll`](Self::poll) after waiting up to `timeout` for something to
    /// arrive; `Ok(0)` when nothing did.
    ///
    /// # Errors
    /// The transport failed.
    fn wait(&mut self, timeout: Duration, f: &mut dyn FnMut(&T)) -> Result<usize, TransportError>;
}

/// Where the sorter's decisions and reports go.
pub trait DecisionSink {
    /// Publishes one decision. Never blocks on a slow receiver.
    ///
    /// # Errors
    ///
    /// [`TransportError::Send`] if the transport could not take the message at all
    /// (out of shared memory, closed session). A slow receiver is not an error.
    fn send_decision(&mut self, d: &SortDecision) -> Result<(), TransportError>;

    /// Publishes one population report. Never blocks on a slow receiver.
    ///
    /// # Errors
    ///
    /// As [`send_decision`](Self::send_decision).
    fn send_report(&mut self, r: &PopulationReport) -> Result<(), TransportError>;

    /// Publishes the answer to a measurement info. Never blocks on a slow receiver.
    ///
    /// # Errors
    ///
    /// As [`send_decision`](Self::send_decision).
    fn send_status(&mut self, s: &MeasurementStatus) -> Result<(), TransportError>;

    /// The counters so far.
    fn stats(&self) -> SinkStats;
}

/// How a zenoh session takes part in the network.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum ZenohMode {
    /// A peer: listens and/or connects on explicit endpoints, routes for its clients
    /// (the default; a sorter that clients connect to directly).
    #[default]
    Peer,
    /// A client of one router or peer (the first of the connect endpoints that
    /// answers): every message goes through it. Behind a lab router, every process is
    /// a client — a zenoh router does not pass declarations between peers that scout
    /// for each other (gossip is off here), and only what goes through the router is
    /// seen by its access control.
    Client,
}

/// Who a zenoh session is and whom it trusts (feature `zenoh-tls`): mutual TLS with a
/// lab CA, and zenoh's username/password authentication. Only paths: no key or password
/// is ever inline in a config. Empty (the default): plain TCP, no authentication.
///
/// A router's access control (`deploy/zenoh/router-lab.json5`) knows a process by its
/// certificate's common name and its username; `deploy/zenoh/make-lab-certs.sh` makes
/// the CA, the certificates and the keys.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ZenohSecurity {
    /// The lab CA's certificate (PEM). Listeners accept only clients with a
    /// certificate it signed (mutual TLS); connectors check the listener against it.
    pub root_ca: Option<std::path::PathBuf>,
    /// This process's certificate (PEM), signed by the lab CA; its common name is the
    /// identity the router's access control knows. Used to connect and to listen.
    pub certificate: Option<std::path::PathBuf>,
    /// The certificate's private key (PEM, unencrypted; keep it mode 0600).
    pub private_key: Option<std::path::PathBuf>,
    /// Username for zenoh's user/password authentication (needs `password_file`).
    pub user: Option<String>,
    /// A file whose first line is the password (keep it mode 0600).
    pub password_file: Option<std::path::PathBuf>,
}

impl ZenohSecurity {
    /// Nothing set: plain TCP, no authentication.
    pub fn is_empty(&self) -> bool {
        *self == ZenohSecurity::default()
    }

    /// Reads the password file: its first line, without the line end.
    ///
    /// # Errors
    ///
    /// [`TransportError::Config`] naming the file, if it cannot be read or is empty;
    /// if a password file is given without a user, or a user without one.
    pub fn password(&self) -> Result<Option<String>, TransportError> {
        match (&self.user, &self.password_file) {
            (None, None) => Ok(None),
            (Some(u), None) => Err(TransportError::Config(format!(
                "zenoh user {u:?} has no password file (give one with the user)"
            ))),
            (None, Some(p)) => Err(TransportError::Config(format!(
                "zenoh password file {}: no user given with it",
                p.display()
            ))),
            (Some(_), Some(p)) => {
                let text = std::fs::read_to_string(p).map_err(|e| {
                    TransportError::Config(format!("zenoh password file {}: {e}", p.display()))
                })?;
                let line = text.lines().next().unwrap_or("");
                if line.is_empty() {
                    return Err(TransportError::Config(format!(
                        "zenoh password file {}: the first line (the password) is empty",
                        p.display()
                    )));
                }
                Ok(Some(line.to_owned()))
            }
        }
    }
}

/// The service names (iceoryx2) or key expressions (zenoh) of one instrument (their
/// settings: [`guvsort_proto::SERVICES`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceNames {
    /// `<prefix>/<instrument>/events` — [`ContourEvent`].
    pub events: String,
    /// `<prefix>/<instrument>/measurements` — [`MeasurementInfo`].
    pub measurements: String,
    /// `<prefix>/<instrument>/decisions` — [`SortDecision`].
    pub decisions: String,
    /// `<prefix>/<instrument>/population` — [`PopulationReport`].
    pub population: String,
    /// `<prefix>/<instrument>/measurement_status` — [`MeasurementStatus`].
    pub measurement_status: String,
    /// `<prefix>/<instrument>/triggers` — `GateTrigger` (the gate's fired pulses).
    pub triggers: String,
}

pub use guvsort_proto::DEFAULT_PREFIX;

impl ServiceNames {
    /// Names under `prefix` (e.g. [`DEFAULT_PREFIX`], may contain `/`) for `instrument`.
    ///
    /// Both parts are restricted to ASCII letters, digits, `-`, `_`, `.` (and `/` inside
    /// the prefix, without empty segments), so that every name is valid for iceoryx2 and
    /// for zenoh (which reserves `*`, `$`, `?`, `#`).
    ///
    /// # Errors
    ///
    /// [`TransportError::Config`] naming the offending part.
    pub fn new(prefix: &str, instrument: &str) -> Result<Self, TransportError> {
        fn ok_segment(s: &str) -> bool {
            !s.is_empty()
                && s.bytes()
                    .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'-' | b'_' | b'.'))
        }
        if !prefix.split('/').all(ok_segment) {
            return Err(TransportError::Config(format!(
                "service prefix {prefix:?}: use ASCII letters, digits, '-', '_', '.', and '/' between non-empty segments"
            )));
        }
        if !ok_segment(instrument) {
            return Err(TransportError::Config(format!(
                "instrument id {instrument:?}: use ASCII letters, digits, '-', '_', '.'"
            )));
        }
        let base = format!("{prefix}/{instrument}");
        Ok(ServiceNames {
            events: format!("{base}/events"),
            measurements: format!("{base}/measurements"),
            decisions: format!("{base}/decisions"),
            population: format!("{base}/population"),
            measurement_status: format!("{base}/measurement_status"),
            triggers: format!("{base}/triggers"),
        })
    }
}

/// What went wrong in a transport. Messages are lowercase and name the service.
#[derive(Debug, Clone, PartialEq, Eq)]
#[non_exhaustive]
pub enum TransportError {
    /// A name, endpoint or option is invalid.
    Config(String),
    /// The service exists with a different payload type (another protocol version, or a
    /// client whose type name / size does not match).
    IncompatibleTypes {
        /// Service name.
        service: String,
        /// The type name this build speaks.
        type_name: &'static str,
    },
    /// The service exists with incompatible settings (history, buffer, overflow).
    IncompatibleQos {
        /// Service name.
        service: String,
        /// What the transport reported.
        detail: String,
    },
    /// Creating a node, session, service or port failed for another reason.
    Setup {
        /// What was being created.
        what: String,
        /// What the transport reported.
        detail: String,
    },
    /// Sending failed.
    Send {
        /// Service name.
        service: String,
        /// What the transport reported.
        detail: String,
    },
    /// Receiving failed.
    Receive {
        /// Service name.
        service: String,
        /// What the transport reported.
        detail: String,
    },
    /// A wait was ended by a signal (SIGINT/SIGTERM).
    Interrupted,
    /// Waiting for a peer or subscriber timed out.
    Timeout(String),
}

impl fmt::Display for TransportError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TransportError::Config(m) => write!(f, "invalid transport configuration: {m}"),
            TransportError::IncompatibleTypes { service, type_name } => write!(
                f,
                "service {service:?} carries a different payload type than {type_name:?} (protocol version mismatch?)"
            ),
            TransportError::IncompatibleQos { service, detail } => {
                write!(f, "service {service:?} exists with incompatible settings: {detail}")
            }
            TransportError::Setup { what, detail } => write!(f, "cannot create {what}: {detail}"),
            TransportError::Send { service, detail } => {
                write!(f, "sending on {service:?} failed: {detail}")
            }
            TransportError::Receive { service, detail } => {
                write!(f, "receiving on {service:?} failed: {detail}")
            }
            TransportError::Interrupted => write!(f, "wait interrupted by a signal"),
            TransportError::Timeout(m) => write!(f, "timed out {m}"),
        }
    }
}

impl std::error::Error for TransportError {}

#[cfg(all(test, any(feature = "iceoryx2", feature = "zenoh")))]
pub(crate) mod test_util {
    use std::sync::atomic::{AtomicU32, Ordering};

    /// A prefix no other test (or nextest process) uses: pid + test name + counter.
    pub fn unique_prefix(test: &str) -> String {
        static COUNTER: AtomicU32 = AtomicU32::new(0);
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        format!("guvsort-test/{}-{}-{}", std::process::id(), test, n)
    }

    /// An event whose contents depend on `i`, so that reordering or corruption shows.
    pub fn event(measurement_id: u32, i: u64) -> guvsort_proto::ContourEvent {
        let mut e = guvsort_proto::ContourEvent::new(measurement_id, i, 1_000 + i, 10 * i);
        let n = 20 + (i as usize * 37) % 500;
        let pts: Vec<(u16, u16)> = (0..n)
            .map(|k| ((k as u16).wrapping_mul(3) ^ i as u16, (k as u16) + i as u16))
            .collect();
        e.set_points(&pts).unwrap();
        e
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_follow_the_scheme() {
        let n = ServiceNames::new("guvsort", "acc-7").unwrap();
        assert_eq!(n.events, "guvsort/acc-7/events");
        assert_eq!(n.measurements, "guvsort/acc-7/measurements");
        assert_eq!(n.decisions, "guvsort/acc-7/decisions");
        assert_eq!(n.population, "guvsort/acc-7/population");
        assert_eq!(n.measurement_status, "guvsort/acc-7/measurement_status");
        // The patterns the layout JSON publishes name the same services.
        for spec in guvsort_proto::SERVICES {
            let name = spec
                .name
                .replace("{prefix}", "guvsort")
                .replace("{instrument}", "acc-7");
            assert!(
                [
                    &n.events,
                    &n.measurements,
                    &n.decisions,
                    &n.population,
                    &n.measurement_status,
                    &n.triggers
                ]
                .contains(&&name),
                "{}",
                spec.kind
            );
        }
        assert!(ServiceNames::new("lab/guvsort", "x").is_ok());
    }

    #[test]
    fn names_refuse_zenoh_wildcards_and_empty_segments() {
        for (p, i) in [
            ("guvsort", "a*"),
            ("guv$", "a"),
            ("a//b", "x"),
            ("", "x"),
            ("g", ""),
            ("g", "a/b"),
        ] {
            assert!(
                matches!(ServiceNames::new(p, i), Err(TransportError::Config(_))),
                "{p:?} {i:?}"
            );
        }
    }
}
