//! zenoh transport: the same four messages over TCP, for a sorter on another host or a
//! client that cannot use shared memory.
//!
//! Each message is one zenoh sample whose payload is the raw bytes of the repr(C) type
//! (`Wire::as_bytes`) — an event may be trimmed to its header and used points
//! (`ContourEvent::trimmed_bytes`, 40 + 4·n bytes; [`EventPublisher`] sends that, the
//! [`Source`] takes both forms); key expressions are the [`ServiceNames`]
//! `<prefix>/<instrument>/{events,measurements,measurement_status,decisions,population}`,
//! with the settings of `guvsort_proto::SERVICES`. Sessions run in
//! peer mode on explicit endpoints only: multicast and gossip scouting are off (no UDP
//! socket is opened), the sorter usually listens (`tcp/127.0.0.1:PORT`) and clients
//! connect, retrying every 100 ms rising to 1 s until the listener is there.
//!
//! Behind a lab router ([`SessionConfig::mode`] = [`ZenohMode::Client`](crate::ZenohMode)):
//! the session is a zenoh client of the one router it connects to, so that every
//! message passes the router's access control; the open fails if the router cannot be
//! reached (or refuses this session) within [`CLIENT_CONNECT_TIMEOUT`].
//!
//! **Security** (feature `zenoh-tls`, [`SessionConfig::security`]): with a certificate
//! and key the session uses mutual TLS, checking the other side against the lab CA —
//! over QUIC (`quic/HOST:PORT`, TLS 1.3 inside QUIC; what the lab router listens on) or
//! over TCP (`tls/HOST:PORT`, see below why not on the sort path); a plain `tcp/`
//! endpoint is then refused. With a user and password file, zenoh's user/password
//! authentication. Every file is checked before zenoh sees it, so a missing one is an
//! error naming the setting and the path. [`Router`] runs a router from a zenoh config
//! file in process (`deploy/zenoh/router-lab.json5`: QUIC with mutual TLS, usrpwd,
//! access control).
//!
//! Reliability is zenoh's default (reliable; the per-publisher setting is unstable API).
//!
//! | key | publisher settings | why |
//! |---|---|---|
//! | `…/events` | `CongestionControl::Block` (replay) | a replay must be complete; acquisition software may choose `Drop` |
//! | `…/measurements` | `Block`, priority `DataHigh` | rare and must arrive before the events that need it |
//! | `…/decisions` | `CongestionControl::Drop` (default, [`SinkOptions`]), priority `RealTime`, **not** express, real-time TX queue 16 batches | a congested link must never block the sorter; batched, a stalled link holds 16 batches of ~900 decisions before one is dropped (express held 16 decisions and lost some silently under load) |
//! | `…/measurement_status` | `Block`, priority `DataHigh` | one per measurement info; the acquisition waits for it |
//! | `…/population` | `Drop`, priority `Data` | the next report replaces a lost one |
//!
//! zenoh's async machinery runs on a tokio multi-thread runtime owned by [`Session`]
//! (zenoh panics on a current-thread runtime). Received samples are moved from zenoh's
//! threads to the caller's synchronous loop through a bounded crossbeam channel.
//!
//! # Behaviour you will run into
//!
//! **Connecting takes time.** `Session::open` returns before the TCP link is up and
//! anything put before a subscriber is known is dropped by zenoh. Publishers therefore
//! offer `wait_for_subscribers` (zenoh matching status) — call it before the first put.
//!
//! **No history.** zenoh (without zenoh-ext) keeps nothing for late joiners: publish the
//! measurement info after `wait_for_subscribers`, and again whenever a sorter may have
//! (re)joined.
//!
//! **Back-pressure.** The channel between zenoh and the hot loop holds
//! [`SourceOptions::queue_capacity`] messages; when it is full new arrivals are dropped
//! and counted ([`SourceStats::queue_full`]) — zenoh's own threads are never blocked by
//! a slow sorter. Decision and report puts never block; what zenoh drops under congestion
//! is not visible to the sender.
//!
//! **Malformed payloads.** A payload whose length is neither the type's size nor (for an
//! event) 40 + 4·`n_points` of its header is counted
//! ([`SourceStats::malformed`]) and skipped; version checks are left to the caller, as on
//! iceoryx2.
//!
//! **TLS over TCP loses messages (zenoh 1.10, upstream eclipse-zenoh/zenoh#2557).**
//! zenoh's `tls/` link shares one rustls stream between the link's reading and writing
//! tasks (an `UnsafeCell`, no lock). While the reader decrypts a batch, rustls parks the
//! connection's state as `Err(HandshakeNotComplete)`; a write that comes in that moment
//! fails with "handshake not complete", zenoh closes the link and the session
//! reconnects — and whatever was in flight on that link is gone. On the live path
//! events come in while decisions go out on the same link all the time, so a replay of
//! a few hundred events through a TLS router lost 32 decisions (a whole flow-control
//! window) in about half the runs and then waited for them (`tests/it/zenoh_tls.rs`,
//! the live-path test, and the zenoh log: `TX task failed: handshake not complete`).
//! Plain TCP has no such state, and zenoh's QUIC link keeps separate send and receive
//! streams (quinn locks its connection state), so the lab router listens on `quic/`
//! with the same certificates, access control and passwords. QUIC's own catch: zenoh
//! closes a QUIC connection at once, discarding what quinn has not sent yet, so a
//! session with a `quic/` endpoint waits [`QUIC_CLOSE_LINGER`] before it closes.
//!
//! **Where to call from.** All methods are synchronous; call them from plain threads (or
//! from a multi-thread tokio runtime via `spawn_blocking`), never from inside a
//! current-thread runtime.

use core::time::Duration;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Instant;

use ::zenoh::bytes::ZBytes;
use ::zenoh::pubsub::{Publisher, Subscriber};
use ::zenoh::qos::{CongestionControl, Priority};
use ::zenoh::{Config, Wait};
use crossbeam_channel::{Receiver, RecvTimeoutError, TryRecvError, TrySendError};
use guvsort_proto::{
    ContourEvent, GateTrigger, MeasurementInfo, MeasurementStatus, PopulationReport, SortDecision,
    Wire,
};

use super::{
    DecisionSink, EventSource, Incoming, ServiceNames, SinkStats, SourceStats, TransportError,
};

/// Endpoints of a session, and how it authenticates.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SessionConfig {
    /// Endpoints to listen on, e.g. `tcp/127.0.0.1:7447` (or `quic/…`, `tls/…`).
    pub listen: Vec<String>,
    /// Endpoints to connect to (retried until they answer), e.g. `quic/router.lab:7447`.
    pub connect: Vec<String>,
    /// Certificates and credentials (feature `zenoh-tls`); empty: none.
    pub security: crate::ZenohSecurity,
    /// Peer (default) or client (everything through one router: a lab router's
    /// access control sees every message).
    pub mode: crate::ZenohMode,
}

/// How long a session in client mode tries to reach its router before the open fails.
pub const CLIENT_CONNECT_TIMEOUT: Duration = Duration::from_secs(5);

/// A file the zenoh config names, checked before zenoh sees it, so that the error names
/// the setting and the path (zenoh's own says neither clearly, and for a connecting
/// session it would only be logged while the connection is retried).
fn readable(what: &str, p: &std::path::Path) -> Result<String, TransportError> {
    std::fs::File::open(p)
        .map_err(|e| TransportError::Config(format!("zenoh {what} {}: {e}", p.display())))?;
    p.to_str().map(str::to_owned).ok_or_else(|| {
        TransportError::Config(format!("zenoh {what} {}: not valid UTF-8", p.display()))
    })
}

/// The TLS and user/password parts of a zenoh config.
fn apply_security(
    c: &mut Config,
    sec: &crate::ZenohSecurity,
    endpoints: &[String],
) -> Result<(), TransportError> {
    if sec.is_empty() {
        return Ok(());
    }
    if !cfg!(feature = "zenoh-tls") {
        return Err(TransportError::Config(
            "zenoh TLS and user/password authentication are not built into this binary (cargo feature \"zenoh-tls\")".into(),
        ));
    }
    let bad = |what: &str, e: ::zenoh::Error| TransportError::Config(format!("zenoh {what}: {e}"));
    let json = |s: &str| serde_json::to_string(s).expect("strings serialize");
    let tls = sec.root_ca.is_some() || sec.certificate.is_some() || sec.private_key.is_some();
    if tls {
        let ca = sec.root_ca.as_deref().ok_or_else(|| {
            TransportError::Config(
                "zenoh TLS: a certificate is given but no root CA to check the peer against".into(),
            )
        })?;
        let ca = readable("TLS root CA", ca)?;
        c.insert_json5("transport/link/tls/root_ca_certificate", &json(&ca))
            .map_err(|e| bad("tls root_ca_certificate", e))?;
        match (&sec.certificate, &sec.private_key) {
            (Some(cert), Some(key)) => {
                let cert = readable("TLS certificate", cert)?;
                let key = readable("TLS private key", key)?;
                for side in ["connect", "listen"] {
                    c.insert_json5(
                        &format!("transport/link/tls/{side}_certificate"),
                        &json(&cert),
                    )
                    .map_err(|e| bad("tls certificate", e))?;
                    c.insert_json5(
                        &format!("transport/link/tls/{side}_private_key"),
                        &json(&key),
                    )
                    .map_err(|e| bad("tls private key", e))?;
                }
                // Mutual TLS: a listener asks its clients for a certificate signed by
                // the CA; a connector presents its own.
                c.insert_json5("transport/link/tls/enable_mtls", "true")
                    .map_err(|e| bad("tls enable_mtls", e))?;
            }
            (None, None) => {}
            (Some(cert), None) => {
                return Err(TransportError::Config(format!(
                    "zenoh TLS certificate {}: no private key given with it",
                    cert.display()
                )))
            }
            (None, Some(key)) => {
                return Err(TransportError::Config(format!(
                    "zenoh TLS private key {}: no certificate given with it",
                    key.display()
                )))
            }
        }
        if let Some(ep) = endpoints.iter().find(|e| e.starts_with("tcp/")) {
            return Err(TransportError::Config(format!(
                "zenoh endpoint {ep:?}: TLS certificates are configured but the endpoint is plain TCP (use quic/HOST:PORT, as the lab router listens, or tls/HOST:PORT)"
            )));
        }
    }
    if let Some(password) = sec.password()? {
        let user = sec.user.as_deref().expect("password() checked the user");
        c.insert_json5("transport/auth/usrpwd/user", &json(user))
            .map_err(|e| bad("auth usrpwd user", e))?;
        c.insert_json5("transport/auth/usrpwd/password", &json(&password))
            .map_err(|e| bad("auth usrpwd password", e))?;
    }
    Ok(())
}

impl SessionConfig {
    fn to_zenoh(&self) -> Result<Config, TransportError> {
        let bad =
            |what: &str, e: ::zenoh::Error| TransportError::Config(format!("zenoh {what}: {e}"));
        let list = |v: &[String]| serde_json::to_string(v).expect("strings serialize");
        let mut c = Config::default();
        let mode = match self.mode {
            crate::ZenohMode::Peer => r#""peer""#,
            crate::ZenohMode::Client => {
                if let Some(ep) = self.listen.first() {
                    return Err(TransportError::Config(format!(
                        "zenoh listen endpoint {ep:?}: a session in client mode does not listen (leave listen empty, or use peer mode)"
                    )));
                }
                r#""client""#
            }
        };
        c.insert_json5("mode", mode).map_err(|e| bad("mode", e))?;
        // zenoh's own message for a malformed endpoint carries its source file and line
        // and no example; say which endpoint, and what one looks like.
        for (what, eps) in [("listen", &self.listen), ("connect", &self.connect)] {
            if let Some(ep) = eps
                .iter()
                .find(|ep| ep.parse::<::zenoh::config::EndPoint>().is_err())
            {
                return Err(TransportError::Config(format!(
                    "zenoh {what} endpoint {ep:?} is not an endpoint: give PROTOCOL/ADDRESS, e.g. tcp/127.0.0.1:7447 (or quic/…, tls/…)"
                )));
            }
        }
        c.insert_json5("listen/endpoints", &list(&self.listen))
            .map_err(|e| bad("listen endpoints", e))?;
        c.insert_json5("connect/endpoints", &list(&self.connect))
            .map_err(|e| bad("connect endpoints", e))?;
        // A peer opens at once and keeps retrying; a client has nothing to do without
        // its router: it retries for CLIENT_CONNECT_TIMEOUT, then the open fails (also
        // when the router refuses it: no or a wrong certificate, a wrong password).
        let client = self.mode == crate::ZenohMode::Client;
        c.insert_json5(
            "connect/exit_on_failure",
            if client { "true" } else { "false" },
        )
        .map_err(|e| bad("connect/exit_on_failure", e))?;
        if client {
            c.insert_json5(
                "connect/timeout_ms",
                &CLIENT_CONNECT_TIMEOUT.as_millis().to_string(),
            )
            .map_err(|e| bad("connect/timeout_ms", e))?;
        }
        c.insert_json5(
            "connect/retry",
            r#"{ period_init_ms: 100, period_max_ms: 1000, period_increase_factor: 2 }"#,
        )
        .map_err(|e| bad("connect/retry", e))?;
        c.insert_json5("scouting/multicast/enabled", "false")
            .map_err(|e| bad("multicast scouting", e))?;
        c.insert_json5("scouting/gossip/enabled", "false")
            .map_err(|e| bad("gossip scouting", e))?;
        // Decisions are express (one batch each): room for 16 instead of 2 in flight
        // before CongestionControl::Drop starts dropping (1 MiB at most).
        c.insert_json5("transport/link/tx/queue/size/real_time", "16")
            .map_err(|e| bad("real-time tx queue size", e))?;
        let endpoints: Vec<String> = self.listen.iter().chain(&self.connect).cloned().collect();
        apply_security(&mut c, &self.security, &endpoints)?;
        Ok(c)
    }
}

/// A zenoh session plus the runtime it runs on, and the key expressions to use.
/// Cheap to clone; all ports of one process can share one session.
#[derive(Clone)]
pub struct Session {
    // Declared first: with the last clone it waits before the session closes.
    _linger: Arc<Linger>,
    names: ServiceNames,
    session: ::zenoh::Session,
    // Declared last: dropped after the session (and with the last clone).
    runtime: Arc<tokio::runtime::Runtime>,
}

/// How long a session with a QUIC endpoint waits before it closes (`Linger`).
pub const QUIC_CLOSE_LINGER: Duration = Duration::from_millis(200);

/// Waits [`QUIC_CLOSE_LINGER`] when the last clone of a session over QUIC goes away,
/// before zenoh closes it: zenoh writes what its queues still hold into the link and
/// then closes the QUIC connection at once, which discards whatever quinn has not yet
/// sent (over TCP the kernel still delivers it) — a sorter that stopped right after
/// its last decision lost the last few (`tests/it/zenoh_tls.rs`, the monitor test).
/// A pause, not a guarantee: zenoh has no flush.
struct Linger(bool);

impl Drop for Linger {
    fn drop(&mut self) {
        if self.0 {
            std::thread::sleep(QUIC_CLOSE_LINGER);
        }
    }
}

impl Session {
    /// Opens a peer session on the configured endpoints.
    ///
    /// # Errors
    ///
    /// [`TransportError::Config`] for an endpoint zenoh cannot parse,
    /// [`TransportError::Setup`] if the runtime cannot start or a listen endpoint cannot
    /// be bound (port in use).
    pub fn open(names: &ServiceNames, config: &SessionConfig) -> Result<Self, TransportError> {
        let cfg = config.to_zenoh()?;
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("guvsort-zenoh")
            .enable_all()
            .build()
            .map_err(|e| TransportError::Setup {
                what: "tokio runtime for zenoh".into(),
                detail: e.to_string(),
            })?;
        let session = runtime
            .block_on(async { ::zenoh::open(cfg).await })
            .map_err(|e| TransportError::Setup {
                what: match config.mode {
                    crate::ZenohMode::Peer => "zenoh session".into(),
                    crate::ZenohMode::Client => format!(
                        "zenoh client session to {:?} (is the router up, and does it accept this certificate, user and password? its log says why it refused)",
                        config.connect
                    ),
                },
                detail: e.to_string(),
            })?;
        let quic = config
            .listen
            .iter()
            .chain(&config.connect)
            .any(|e| e.starts_with("quic/"));
        Ok(Session {
            _linger: Arc::new(Linger(quic)),
            names: names.clone(),
            session,
            runtime: Arc::new(runtime),
        })
    }

    /// The key expressions in use.
    pub fn names(&self) -> &ServiceNames {
        &self.names
    }

    /// Number of zenoh peers currently connected.
    pub fn peers(&self) -> usize {
        self.session.info().peers_zid().wait().count()
    }

    /// Number of zenoh routers currently connected (0 while a router refuses this
    /// session: no or a wrong certificate, a wrong password).
    pub fn routers(&self) -> usize {
        self.session.info().routers_zid().wait().count()
    }

    fn publisher(
        &self,
        key: &str,
        cc: CongestionControl,
        prio: Priority,
        express: bool,
    ) -> Result<Publisher<'static>, TransportError> {
        let _rt = self.runtime.enter();
        self.session
            .declare_publisher(key.to_owned())
            .congestion_control(cc)
            .priority(prio)
            .express(express)
            .wait()
            .map_err(|e| TransportError::Setup {
                what: format!("zenoh publisher on {key:?}"),
                detail: e.to_string(),
            })
    }

    fn subscriber<T: Send + 'static>(
        &self,
        key: &str,
        tx: crossbeam_channel::Sender<T>,
        wrap: fn(ZBytes) -> T,
        full: Arc<AtomicU64>,
    ) -> Result<Subscriber<()>, TransportError> {
        let _rt = self.runtime.enter();
        self.session
            .declare_subscriber(key.to_owned())
            .callback(
                move |sample| match tx.try_send(wrap(sample.payload().clone())) {
                    Ok(()) | Err(TrySendError::Disconnected(_)) => {}
                    Err(TrySendError::Full(_)) => {
                        full.fetch_add(1, Ordering::Relaxed);
                    }
                },
            )
            .wait()
            .map_err(|e| TransportError::Setup {
                what: format!("zenoh subscriber on {key:?}"),
                detail: e.to_string(),
            })
    }
}

/// A zenoh router in this process, from a zenoh (json5) config file such as
/// `deploy/zenoh/router-lab.json5` — what `zenohd -c FILE` runs, without needing a
/// `zenohd` of the same zenoh version. The tests open the lab router this way.
pub struct Router {
    session: ::zenoh::Session,
    // Declared last: dropped after the session.
    _runtime: tokio::runtime::Runtime,
}

impl Router {
    /// Opens a router from `file`, with `overrides` (zenoh config path, json5 value)
    /// applied on top, e.g. `("listen/endpoints", r#"["quic/127.0.0.1:7447"]"#)`.
    ///
    /// # Errors
    ///
    /// [`TransportError::Config`] naming the file (or the override) if zenoh cannot
    /// read or accept it, or if it is not in router mode; [`TransportError::Setup`] if
    /// the router cannot start (port in use, a certificate zenoh cannot load).
    pub fn open(
        file: &std::path::Path,
        overrides: &[(&str, &str)],
    ) -> Result<Self, TransportError> {
        let mut c = Config::from_file(file)
            .map_err(|e| TransportError::Config(format!("zenoh config {}: {e}", file.display())))?;
        for (key, value) in overrides {
            c.insert_json5(key, value).map_err(|e| {
                TransportError::Config(format!(
                    "zenoh config {}: {key} = {value}: {e}",
                    file.display()
                ))
            })?;
        }
        if c.get_json("mode").ok().as_deref() != Some("\"router\"") {
            return Err(TransportError::Config(format!(
                "zenoh config {}: mode is not \"router\"",
                file.display()
            )));
        }
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .thread_name("guvsort-zenoh-router")
            .enable_all()
            .build()
            .map_err(|e| TransportError::Setup {
                what: "tokio runtime for the zenoh router".into(),
                detail: e.to_string(),
            })?;
        let session = runtime
            .block_on(async { ::zenoh::open(c).await })
            .map_err(|e| TransportError::Setup {
                what: format!("zenoh router from {}", file.display()),
                detail: e.to_string(),
            })?;
        Ok(Router {
            session,
            _runtime: runtime,
        })
    }

    /// The router's zenoh id (to tell it apart in logs).
    pub fn zid(&self) -> String {
        self.session.zid().to_string()
    }
}

fn send_error(key: &str, e: ::zenoh::Error) -> TransportError {
    TransportError::Send {
        service: key.to_owned(),
        detail: e.to_string(),
    }
}

fn wait_for_match(p: &Publisher<'static>, timeout: Duration) -> Result<(), TransportError> {
    let deadline = Instant::now() + timeout;
    loop {
        let matching = p
            .matching_status()
            .wait()
            .map_err(|e| TransportError::Receive {
                service: p.key_expr().to_string(),
                detail: e.to_string(),
            })?
            .matching();
        if matching {
            return Ok(());
        }
        if Instant::now() >= deadline {
            return Err(TransportError::Timeout(format!(
                "waiting for a subscriber on {:?}",
                p.key_expr().as_str()
            )));
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

// ---------------------------------------------------------------------------------------
// Sorter side
// ---------------------------------------------------------------------------------------

/// Options of a [`Source`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SourceOptions {
    /// Messages (events + measurements) buffered between zenoh and the hot loop.
    pub queue_capacity: usize,
}

impl Default for SourceOptions {
    fn default() -> Self {
        SourceOptions {
            queue_capacity: 1024,
        }
    }
}

enum Msg {
    Measurement(ZBytes),
    Event(ZBytes),
}

/// The sorter's input over zenoh.
pub struct Source {
    names: ServiceNames,
    rx: Receiver<Msg>,
    queue_full: Arc<AtomicU64>,
    // One decode buffer: events are copied once out of the zenoh payload, then lent.
    scratch: Box<ContourEvent>,
    stats: SourceStats,
    last: Option<(u32, u64)>,
    _events: Subscriber<()>,
    _measurements: Subscriber<()>,
    _session: Session,
}

impl Source {
    /// Subscribes to `…/events` and `…/measurements`.
    ///
    /// # Errors
    ///
    /// [`TransportError::Setup`] if zenoh refuses a subscriber.
    pub fn new(session: &Session, options: SourceOptions) -> Result<Self, TransportError> {
        let (tx, rx) = crossbeam_channel::bounded(options.queue_capacity.max(1));
        let queue_full = Arc::new(AtomicU64::new(0));
        let names = session.names.clone();
        // Measurements first: a publisher waits for the *events* subscriber before it
        // sends the measurement info, which must then already have a receiver
        // (declarations travel in order), else its first events are UNKNOWN_MEASUREMENT.
        let measurements = session.subscriber(
            &names.measurements,
            tx.clone(),
            Msg::Measurement,
            Arc::clone(&queue_full),
        )?;
        let events = session.subscriber(&names.events, tx, Msg::Event, Arc::clone(&queue_full))?;
        Ok(Source {
            names,
            rx,
            queue_full,
            scratch: Box::new(ContourEvent::new(0, 0, 0, 0)),
            stats: SourceStats::default(),
            last: None,
            _events: events,
            _measurements: measurements,
            _session: session.clone(),
        })
    }

    fn handle(&mut self, msg: Msg, f: &mut dyn FnMut(Incoming<'_>)) -> bool {
        match msg {
            Msg::Measurement(b) => {
                // Length only: a wrong version is for the caller to judge, as on iceoryx2.
                let mut m = MeasurementInfo::new(0, 0.0, 0.0, 0.0);
                if m.copy_from_bytes(&b.to_bytes()).is_err() {
                    self.stats.malformed += 1;
                    return false;
                }
                self.stats.measurements += 1;
                f(Incoming::Measurement(m));
            }
            Msg::Event(b) => {
                // The whole struct, or its header and used points only (trimmed).
                if self.scratch.copy_from_payload(&b.to_bytes()).is_err() {
                    self.stats.malformed += 1;
                    return false;
                }
                super::count_gap(&mut self.stats, &mut self.last, &self.scratch);
                self.stats.events += 1;
                f(Incoming::Event(&self.scratch));
            }
        }
        true
    }
}

impl EventSource for Source {
    fn poll(&mut self, f: &mut dyn FnMut(Incoming<'_>)) -> Result<usize, TransportError> {
        let mut n = 0;
        loop {
            match self.rx.try_recv() {
                Ok(msg) => n += usize::from(self.handle(msg, f)),
                Err(TryRecvError::Empty) => break,
                Err(TryRecvError::Disconnected) => {
                    return Err(TransportError::Receive {
                        service: self.names.events.clone(),
                        detail: "zenoh subscribers are gone".into(),
                    })
                }
            }
        }
        Ok(n)
    }

    fn wait(
        &mut self,
        timeout: Duration,
        f: &mut dyn FnMut(Incoming<'_>),
    ) -> Result<usize, TransportError> {
        let deadline = Instant::now() + timeout;
        loop {
            let first = match self.rx.recv_deadline(deadline) {
                Ok(m) => m,
                Err(RecvTimeoutError::Timeout) => {
                    self.stats.silent_timeouts += 1;
                    return Ok(0);
                }
                Err(RecvTimeoutError::Disconnected) => {
                    return Err(TransportError::Receive {
                        service: self.names.events.clone(),
                        detail: "zenoh subscribers are gone".into(),
                    })
                }
            };
            let n = usize::from(self.handle(first, f)) + self.poll(f)?;
            if n > 0 {
                return Ok(n);
            }
            // Only malformed payloads arrived: keep waiting for the rest of the timeout.
        }
    }

    fn stats(&self) -> SourceStats {
        SourceStats {
            queue_full: self.queue_full.load(Ordering::Relaxed),
            ..self.stats
        }
    }
}

/// Options of a [`Sink`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SinkOptions {
    /// `false` (default, production): a decision that cannot be queued within zenoh's
    /// `wait_before_drop` (1 ms) is dropped — the sorter never stalls. `true`: the put
    /// waits for the link (for tests and offline replays that must see every decision).
    pub block_when_congested: bool,
}

/// The sorter's output over zenoh.
pub struct Sink {
    names: ServiceNames,
    decisions: Publisher<'static>,
    population: Publisher<'static>,
    status: Publisher<'static>,
    stats: SinkStats,
    _session: Session,
}

impl Sink {
    /// Declares the `…/decisions` and `…/population` publishers.
    ///
    /// # Errors
    ///
    /// [`TransportError::Setup`] if zenoh refuses a publisher.
    pub fn new(session: &Session, options: SinkOptions) -> Result<Self, TransportError> {
        let names = session.names.clone();
        let cc = if options.block_when_congested {
            CongestionControl::Block
        } else {
            CongestionControl::Drop
        };
        // Not express: a stalled link then holds up to 16 *batches* of decisions (about
        // 900 each) before CongestionControl::Drop drops any, instead of 16 decisions
        // (one express message per batch). An idle link sends a message at once either
        // way. See guvsort_proto::DECISIONS_SERVICE.
        let express = guvsort_proto::DECISIONS_SERVICE
            .zenoh
            .is_some_and(|z| z.express);
        let decisions = session.publisher(&names.decisions, cc, Priority::RealTime, express)?;
        let status = session.publisher(
            &names.measurement_status,
            CongestionControl::Block,
            Priority::DataHigh,
            false,
        )?;
        let population = session.publisher(
            &names.population,
            CongestionControl::Drop,
            Priority::Data,
            false,
        )?;
        Ok(Sink {
            names,
            decisions,
            population,
            status,
            stats: SinkStats::default(),
            _session: session.clone(),
        })
    }

    /// Waits until a subscriber (gate) matches `…/decisions`.
    ///
    /// # Errors
    ///
    /// [`TransportError::Timeout`] if none appears within `timeout`.
    pub fn wait_for_decision_subscribers(&self, timeout: Duration) -> Result<(), TransportError> {
        wait_for_match(&self.decisions, timeout)
    }

    /// Waits until a subscriber (monitor) matches `…/population`.
    ///
    /// # Errors
    ///
    /// [`TransportError::Timeout`] if none appears within `timeout`.
    pub fn wait_for_report_subscribers(&self, timeout: Duration) -> Result<(), TransportError> {
        wait_for_match(&self.population, timeout)
    }
}

impl DecisionSink for Sink {
    fn send_decision(&mut self, d: &SortDecision) -> Result<(), TransportError> {
        self.decisions
            .put(d.as_bytes())
            .wait()
            .map_err(|e| send_error(&self.names.decisions, e))?;
        self.stats.decisions_sent += 1;
        Ok(())
    }

    fn send_report(&mut self, r: &PopulationReport) -> Result<(), TransportError> {
        self.population
            .put(r.as_bytes())
            .wait()
            .map_err(|e| send_error(&self.names.population, e))?;
        self.stats.reports_sent += 1;
        Ok(())
    }

    fn send_status(&mut self, st: &MeasurementStatus) -> Result<(), TransportError> {
        self.status
            .put(st.as_bytes())
            .wait()
            .map_err(|e| send_error(&self.names.measurement_status, e))
    }

    fn stats(&self) -> SinkStats {
        self.stats
    }
}

// ---------------------------------------------------------------------------------------
// Client side
// ---------------------------------------------------------------------------------------

/// Publishes events and measurement info (replay, an acquisition simulator).
pub struct EventPublisher {
    names: ServiceNames,
    events: Publisher<'static>,
    measurements: Publisher<'static>,
    full_payload: bool,
    _session: Session,
}

impl EventPublisher {
    /// Declares the `…/events` and `…/measurements` publishers. With `block_when_congested`
    /// a put waits for the link instead of dropping (what a replay wants).
    ///
    /// # Errors
    ///
    /// [`TransportError::Setup`] if zenoh refuses a publisher.
    pub fn new(session: &Session, block_when_congested: bool) -> Result<Self, TransportError> {
        let names = session.names.clone();
        let cc = if block_when_congested {
            CongestionControl::Block
        } else {
            CongestionControl::Drop
        };
        let events = session.publisher(&names.events, cc, Priority::Data, false)?;
        let measurements = session.publisher(
            &names.measurements,
            CongestionControl::Block,
            Priority::DataHigh,
            false,
        )?;
        Ok(EventPublisher {
            names,
            events,
            measurements,
            full_payload: false,
            _session: session.clone(),
        })
    }

    /// Waits until a sorter subscribes to both `…/events` and `…/measurements`.
    ///
    /// # Errors
    ///
    /// [`TransportError::Timeout`] if none appears within `timeout`.
    pub fn wait_for_subscribers(&self, timeout: Duration) -> Result<(), TransportError> {
        let deadline = Instant::now() + timeout;
        wait_for_match(&self.events, timeout)?;
        wait_for_match(
            &self.measurements,
            deadline.saturating_duration_since(Instant::now()),
        )
    }

    /// Puts measurement info.
    ///
    /// # Errors
    ///
    /// [`TransportError::Send`] if zenoh refuses the put (closed session).
    pub fn publish_measurement(&mut self, m: &MeasurementInfo) -> Result<(), TransportError> {
        self.measurements
            .put(m.as_bytes())
            .wait()
            .map_err(|e| send_error(&self.names.measurements, e))
    }

    /// `true`: [`publish_event`](Self::publish_event) sends the whole 16 424-byte struct
    /// (as protocol version 1 peers did; the sorter takes both) instead of the trimmed
    /// payload — for the bench's comparison.
    pub fn set_full_payload(&mut self, full: bool) {
        self.full_payload = full;
    }

    /// Puts one event, trimmed to its header and used points (40 + 4·`n_points` bytes,
    /// [`ContourEvent::trimmed_bytes`]).
    ///
    /// # Errors
    ///
    /// [`TransportError::Send`] if zenoh refuses the put (closed session).
    pub fn publish_event(&mut self, e: &ContourEvent) -> Result<(), TransportError> {
        let payload = if self.full_payload {
            e.as_bytes()
        } else {
            e.trimmed_bytes()
        };
        self.events
            .put(payload)
            .wait()
            .map_err(|err| send_error(&self.names.events, err))
    }
}

/// A client subscription to `…/decisions` ([`DecisionSubscriber`]) or `…/population`
/// ([`ReportSubscriber`]).
pub struct Subscription<T: Wire> {
    key: String,
    rx: Receiver<ZBytes>,
    queue_full: Arc<AtomicU64>,
    malformed: u64,
    _sub: Subscriber<()>,
    _session: Session,
    _t: core::marker::PhantomData<T>,
}

/// A gate's view of the decisions.
pub type DecisionSubscriber = Subscription<SortDecision>;
/// A monitor's view of the population reports.
pub type ReportSubscriber = Subscription<PopulationReport>;
/// An acquisition's view of the sorter's answers to its measurements.
pub type StatusSubscriber = Subscription<MeasurementStatus>;

impl Subscription<MeasurementStatus> {
    /// Subscribes to `…/measurement_status`, buffering up to `capacity` statuses.
    ///
    /// # Errors
    ///
    /// [`TransportError::Setup`] if zenoh refuses the subscriber.
    pub fn new(session: &Session, capacity: usize) -> Result<Self, TransportError> {
        Self::open(session, &session.names.measurement_status.clone(), capacity)
    }
}

impl Subscription<SortDecision> {
    /// Subscribes to `…/decisions`, buffering up to `capacity` decisions.
    ///
    /// # Errors
    ///
    /// [`TransportError::Setup`] if zenoh refuses the subscriber.
    pub fn new(session: &Session, capacity: usize) -> Result<Self, TransportError> {
        Self::open(session, &session.names.decisions.clone(), capacity)
    }
}

impl Subscription<GateTrigger> {
    /// Subscribes to `…/triggers` (a DAQ's view of the gate's pulses), buffering up to
    /// `capacity` triggers.
    ///
    /// # Errors
    ///
    /// [`TransportError::Setup`] if zenoh refuses the subscriber.
    pub fn new(session: &Session, capacity: usize) -> Result<Self, TransportError> {
        Self::open(session, &session.names.triggers.clone(), capacity)
    }
}

/// The gate's publisher of fired pulses on `…/triggers`: express (sent at once),
/// priority `RealTime`, `CongestionControl::Drop` (the gate never waits); see
/// `guvsort_proto::TRIGGERS_SERVICE`.
pub struct TriggerPublisher {
    publisher: Publisher<'static>,
    key: String,
    _session: Session,
}

impl TriggerPublisher {
    /// Declares the publisher.
    ///
    /// # Errors
    ///
    /// [`TransportError::Setup`] if zenoh refuses it.
    pub fn new(session: &Session) -> Result<Self, TransportError> {
        let key = session.names.triggers.clone();
        let express = guvsort_proto::TRIGGERS_SERVICE
            .zenoh
            .is_some_and(|z| z.express);
        let publisher =
            session.publisher(&key, CongestionControl::Drop, Priority::RealTime, express)?;
        Ok(TriggerPublisher {
            publisher,
            key,
            _session: session.clone(),
        })
    }

    /// Waits until a subscriber matches `…/triggers`.
    ///
    /// # Errors
    ///
    /// [`TransportError::Timeout`] if none appears within `timeout`.
    pub fn wait_for_subscribers(&self, timeout: Duration) -> Result<(), TransportError> {
        wait_for_match(&self.publisher, timeout)
    }

    /// Publishes one trigger (never blocks: a congested link drops it).
    ///
    /// # Errors
    ///
    /// zenoh refused the put.
    pub fn publish(&mut self, t: &GateTrigger) -> Result<(), TransportError> {
        self.publisher
            .put(t.as_bytes())
            .wait()
            .map_err(|e| send_error(&self.key, e))
    }
}

impl Subscription<PopulationReport> {
    /// Subscribes to `…/population`, buffering up to `capacity` reports.
    ///
    /// # Errors
    ///
    /// [`TransportError::Setup`] if zenoh refuses the subscriber.
    pub fn new(session: &Session, capacity: usize) -> Result<Self, TransportError> {
        Self::open(session, &session.names.population.clone(), capacity)
    }
}

impl<T: Wire> Subscription<T> {
    fn open(session: &Session, key: &str, capacity: usize) -> Result<Self, TransportError> {
        let (tx, rx) = crossbeam_channel::bounded(capacity.max(1));
        let queue_full = Arc::new(AtomicU64::new(0));
        let sub = session.subscriber(key, tx, |b| b, Arc::clone(&queue_full))?;
        Ok(Subscription {
            key: key.to_owned(),
            rx,
            queue_full,
            malformed: 0,
            _sub: sub,
            _session: session.clone(),
            _t: core::marker::PhantomData,
        })
    }

    fn handle(&mut self, b: ZBytes, f: &mut impl FnMut(&T)) -> bool {
        match T::from_bytes(&b.to_bytes()) {
            Ok(v) => {
                f(&v);
                true
            }
            Err(_) => {
                self.malformed += 1;
                false
            }
        }
    }

    /// Hands every received, valid message to `f` without waiting; returns how many.
    ///
    /// # Errors
    ///
    /// [`TransportError::Receive`] if the subscriber is gone.
    pub fn poll(&mut self, mut f: impl FnMut(&T)) -> Result<usize, TransportError> {
        let mut n = 0;
        loop {
            match self.rx.try_recv() {
                Ok(b) => n += usize::from(self.handle(b, &mut f)),
                Err(TryRecvError::Empty) => return Ok(n),
                Err(TryRecvError::Disconnected) => {
                    return Err(TransportError::Receive {
                        service: self.key.clone(),
                        detail: "subscriber is gone".into(),
                    })
                }
            }
        }
    }

    /// Like [`poll`](Self::poll) after waiting up to `timeout` for a message; `Ok(0)`
    /// when none came.
    ///
    /// # Errors
    ///
    /// As [`poll`](Self::poll).
    pub fn wait(
        &mut self,
        timeout: Duration,
        mut f: impl FnMut(&T),
    ) -> Result<usize, TransportError> {
        match self.rx.recv_timeout(timeout) {
            Ok(b) => {
                let n = usize::from(self.handle(b, &mut f));
                Ok(n + self.poll(f)?)
            }
            Err(RecvTimeoutError::Timeout) => Ok(0),
            Err(RecvTimeoutError::Disconnected) => Err(TransportError::Receive {
                service: self.key.clone(),
                detail: "subscriber is gone".into(),
            }),
        }
    }

    /// Messages dropped because the buffer was full, and payloads that were not a valid
    /// `T` (wrong length or version).
    pub fn losses(&self) -> (u64, u64) {
        (self.queue_full.load(Ordering::Relaxed), self.malformed)
    }
}

/// A subscription to an explicit key expression, which may hold wildcards (e.g.
/// `guvsort/*/population` for every instrument of a prefix), that hands each message
/// to the caller with the key it was published on (so the instrument can be told
/// apart). For monitors and the dashboard, not for the sort path: each message's key
/// is copied into a `String`.
pub struct KeyedSubscription<T: Wire> {
    key: String,
    rx: Receiver<(String, ZBytes)>,
    queue_full: Arc<AtomicU64>,
    malformed: u64,
    _sub: Subscriber<()>,
    _session: Session,
    _t: core::marker::PhantomData<T>,
}

impl<T: Wire> KeyedSubscription<T> {
    /// Subscribes to `key_expr` (zenoh syntax: `*` one chunk, `**` any), buffering up
    /// to `capacity` messages.
    ///
    /// # Errors
    ///
    /// [`TransportError::Setup`] if zenoh refuses the key expression or the subscriber.
    pub fn new(session: &Session, key_expr: &str, capacity: usize) -> Result<Self, TransportError> {
        let (tx, rx) = crossbeam_channel::bounded(capacity.max(1));
        let queue_full = Arc::new(AtomicU64::new(0));
        let full = Arc::clone(&queue_full);
        let sub = {
            let _rt = session.runtime.enter();
            session
                .session
                .declare_subscriber(key_expr.to_owned())
                .callback(move |sample| {
                    match tx.try_send((
                        sample.key_expr().as_str().to_owned(),
                        sample.payload().clone(),
                    )) {
                        Ok(()) | Err(TrySendError::Disconnected(_)) => {}
                        Err(TrySendError::Full(_)) => {
                            full.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                })
                .wait()
                .map_err(|e| TransportError::Setup {
                    what: format!("zenoh subscriber on {key_expr:?}"),
                    detail: e.to_string(),
                })?
        };
        Ok(KeyedSubscription {
            key: key_expr.to_owned(),
            rx,
            queue_full,
            malformed: 0,
            _sub: sub,
            _session: session.clone(),
            _t: core::marker::PhantomData,
        })
    }

    /// Waits up to `timeout` for a message, then hands it and all others queued to `f`
    /// with their keys; returns how many valid ones.
    ///
    /// # Errors
    ///
    /// [`TransportError::Receive`] if the subscriber is gone.
    pub fn wait(
        &mut self,
        timeout: Duration,
        mut f: impl FnMut(&str, &T),
    ) -> Result<usize, TransportError> {
        let gone = |key: &str| TransportError::Receive {
            service: key.to_owned(),
            detail: "subscriber is gone".into(),
        };
        let mut n = 0;
        let mut next = match self.rx.recv_timeout(timeout) {
            Ok(m) => Some(m),
            Err(RecvTimeoutError::Timeout) => return Ok(0),
            Err(RecvTimeoutError::Disconnected) => return Err(gone(&self.key)),
        };
        while let Some((key, b)) = next {
            match T::from_bytes(&b.to_bytes()) {
                Ok(v) => {
                    f(&key, &v);
                    n += 1;
                }
                Err(_) => self.malformed += 1,
            }
            next = match self.rx.try_recv() {
                Ok(m) => Some(m),
                Err(TryRecvError::Empty) => None,
                Err(TryRecvError::Disconnected) => return Err(gone(&self.key)),
            };
        }
        Ok(n)
    }

    /// Messages dropped because the buffer was full, and invalid payloads.
    pub fn losses(&self) -> (u64, u64) {
        (self.queue_full.load(Ordering::Relaxed), self.malformed)
    }
}

impl crate::EventFeed for EventPublisher {
    fn publish_measurement(&mut self, m: &MeasurementInfo) -> Result<(), TransportError> {
        EventPublisher::publish_measurement(self, m)
    }
    fn publish_event(&mut self, e: &ContourEvent) -> Result<(), TransportError> {
        EventPublisher::publish_event(self, e)
    }
    fn wait_for_sorter(&self, timeout: Duration) -> Result<(), TransportError> {
        self.wait_for_subscribers(timeout)
    }
    fn set_full_payload(&mut self, full: bool) {
        EventPublisher::set_full_payload(self, full);
    }
}

impl<T: Wire> crate::Subscriber<T> for Subscription<T> {
    fn poll(&mut self, f: &mut dyn FnMut(&T)) -> Result<usize, TransportError> {
        Subscription::poll(self, f)
    }
    fn wait(&mut self, timeout: Duration, f: &mut dyn FnMut(&T)) -> Result<usize, TransportError> {
        Subscription::wait(self, timeout, f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_util::{event, unique_prefix};
    use guvsort_proto::{ReasonCode, Verdict};

    const TIMEOUT: Duration = Duration::from_secs(20);

    fn free_port() -> u16 {
        std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port()
    }

    /// A listening (sorter) and a connecting (client) session on a fresh port.
    fn pair(test: &str) -> (Session, Session) {
        let names = ServiceNames::new(&unique_prefix(test), "inst").unwrap();
        let ep = format!("tcp/127.0.0.1:{}", free_port());
        let server = Session::open(
            &names,
            &SessionConfig {
                listen: vec![ep.clone()],
                connect: vec![],
                ..Default::default()
            },
        )
        .unwrap();
        let client = Session::open(
            &names,
            &SessionConfig {
                listen: vec![],
                connect: vec![ep],
                ..Default::default()
            },
        )
        .unwrap();
        (server, client)
    }

    /// Why `replay --to zenoh` once lost 18 decisions that serve counted as sent: the
    /// decisions publisher used `CongestionControl::Drop` with express messages, one per
    /// batch, and at most 16 batches queue per priority, so a TX thread stalled for 16
    /// decisions' time (4 ms at 4000 events/s on a loaded machine) dropped the next ones
    /// without a trace (measured with this burst: express kept 10 184 and 19 841 of
    /// 20 000; batched 20 000 and 20 000). The production Sink (Drop, not express) must
    /// deliver a burst completely, three times over.
    #[test]
    fn a_burst_of_decisions_through_the_dropping_sink_loses_none() {
        for round in 0..3 {
            let (server, client) = pair("zburst");
            let mut sub = DecisionSubscriber::new(&client, 1 << 16).unwrap();
            let mut sink = Sink::new(&server, SinkOptions::default()).unwrap();
            sink.wait_for_decision_subscribers(TIMEOUT).unwrap();
            let ev = event(1, 0);
            let n = 20_000u64;
            for i in 0..n {
                let mut d = SortDecision::new(&ev, Verdict::NoSort, ReasonCode::WARMUP);
                d.event_index = i;
                sink.send_decision(&d).unwrap();
            }
            let (mut got, mut last) = (0u64, None);
            let deadline = Instant::now() + TIMEOUT;
            while got < n && Instant::now() < deadline {
                got += sub
                    .wait(Duration::from_millis(50), |d| {
                        assert!(
                            last.is_none_or(|l| d.event_index == l + 1),
                            "in order, no gap"
                        );
                        last = Some(d.event_index);
                    })
                    .unwrap() as u64;
            }
            assert_eq!(
                got, n,
                "round {round}: decisions received of a burst through a Drop sink"
            );
        }
    }

    #[test]
    fn events_and_decisions_round_trip() {
        let (server, client) = pair("zroundtrip");
        let mut src = Source::new(&server, SourceOptions::default()).unwrap();
        // Blocking, so that every decision must arrive (the default drops under
        // congestion, which a loaded CI machine can produce).
        let mut sink = Sink::new(
            &server,
            SinkOptions {
                block_when_congested: true,
            },
        )
        .unwrap();
        let mut publ = EventPublisher::new(&client, true).unwrap();
        let mut gate = DecisionSubscriber::new(&client, 1024).unwrap();
        publ.wait_for_subscribers(TIMEOUT).unwrap();
        sink.wait_for_decision_subscribers(TIMEOUT).unwrap();
        assert!(server.peers() >= 1);

        let m = MeasurementInfo::new(4, 0.34, 0.04, 20.0);
        publ.publish_measurement(&m).unwrap();
        const N: u64 = 200;
        let sent: Vec<ContourEvent> = (0..N).map(|i| event(4, i)).collect();
        for e in &sent {
            publ.publish_event(e).unwrap();
        }

        let (mut ms, mut got) = (Vec::new(), Vec::new());
        let deadline = Instant::now() + TIMEOUT;
        while got.len() < sent.len() {
            assert!(
                Instant::now() < deadline,
                "only {} of {N} events arrived",
                got.len()
            );
            src.wait(Duration::from_millis(200), &mut |inc| match inc {
                Incoming::Measurement(m) => ms.push(m),
                Incoming::Event(e) => {
                    got.push(*e);
                    let mut d = SortDecision::new(e, Verdict::Sort, ReasonCode::SORT);
                    d.set_ln_k(Some(-(e.event_index as f64)));
                    sink.send_decision(&d).unwrap();
                }
            })
            .unwrap();
        }
        assert_eq!(ms.len(), 1);
        assert_eq!(ms[0].as_bytes(), m.as_bytes());
        assert!(
            got.iter()
                .zip(&sent)
                .all(|(g, s)| g.as_bytes() == s.as_bytes()),
            "same bytes, same order"
        );
        let st = src.stats();
        assert_eq!(
            (st.events, st.sequence_gaps, st.queue_full, st.malformed),
            (N, 0, 0, 0)
        );

        let mut decisions = Vec::new();
        let deadline = Instant::now() + TIMEOUT;
        while decisions.len() < sent.len() && Instant::now() < deadline {
            gate.wait(Duration::from_millis(200), |d| decisions.push(*d))
                .unwrap();
        }
        assert_eq!(decisions.len(), sent.len());
        for (d, e) in decisions.iter().zip(&sent) {
            assert_eq!(
                (d.event_index, d.acq_timestamp_ns, d.ln_k()),
                (e.event_index, e.timestamp_ns, Some(-(e.event_index as f64)))
            );
        }
    }

    #[test]
    fn reports_reach_a_monitor() {
        let (server, client) = pair("zreports");
        let mut sink = Sink::new(&server, SinkOptions::default()).unwrap();
        let mut monitor = ReportSubscriber::new(&client, 8).unwrap();
        sink.wait_for_report_subscribers(TIMEOUT).unwrap();
        let mut r = PopulationReport::new(2, 7, 1234);
        r.events_in = 99;
        sink.send_report(&r).unwrap();
        let mut got = Vec::new();
        let deadline = Instant::now() + TIMEOUT;
        while got.is_empty() && Instant::now() < deadline {
            monitor
                .wait(Duration::from_millis(200), |r| got.push(*r))
                .unwrap();
        }
        assert_eq!(got.len(), 1);
        assert_eq!(got[0].as_bytes(), r.as_bytes());
    }

    #[test]
    fn default_drop_qos_delivers_a_decision_on_an_idle_link() {
        let (server, client) = pair("zdropqos");
        let mut sink = Sink::new(&server, SinkOptions::default()).unwrap();
        let mut gate = DecisionSubscriber::new(&client, 16).unwrap();
        sink.wait_for_decision_subscribers(TIMEOUT).unwrap();
        // One message into empty queues is never dropped, whatever the load.
        let d = SortDecision::new(&event(1, 5), Verdict::Reject, ReasonCode::REJECT_POROSITY);
        sink.send_decision(&d).unwrap();
        let mut got = Vec::new();
        let deadline = Instant::now() + TIMEOUT;
        while got.is_empty() && Instant::now() < deadline {
            gate.wait(Duration::from_millis(200), |d| got.push(*d))
                .unwrap();
        }
        assert_eq!(got.len(), 1);
        assert_eq!(got[0].as_bytes(), d.as_bytes());
        assert_eq!(gate.losses(), (0, 0));
    }

    #[test]
    fn full_queue_drops_and_counts_instead_of_blocking_zenoh() {
        let (server, client) = pair("zqueue");
        let mut src = Source::new(&server, SourceOptions { queue_capacity: 4 }).unwrap();
        let mut publ = EventPublisher::new(&client, true).unwrap();
        publ.wait_for_subscribers(TIMEOUT).unwrap();
        const N: u64 = 20;
        for i in 0..N {
            publ.publish_event(&event(1, i)).unwrap();
        }
        // Nothing is read until every event is accounted for: queued (4) or dropped.
        let deadline = Instant::now() + TIMEOUT;
        while src.stats().queue_full < N - 4 {
            assert!(
                Instant::now() < deadline,
                "drops counted: {}",
                src.stats().queue_full
            );
            std::thread::sleep(Duration::from_millis(5));
        }
        let mut got = Vec::new();
        src.poll(&mut |inc| {
            if let Incoming::Event(e) = inc {
                got.push(e.event_index)
            }
        })
        .unwrap();
        assert_eq!(
            got,
            vec![0, 1, 2, 3],
            "the oldest four were queued, the rest dropped"
        );
        assert_eq!(src.stats().queue_full, N - 4);
    }

    #[test]
    fn wrong_length_payload_is_counted_not_delivered() {
        let (server, client) = pair("zmalformed");
        let mut src = Source::new(&server, SourceOptions::default()).unwrap();
        let raw = client
            .publisher(
                &client.names.events,
                CongestionControl::Block,
                Priority::Data,
                false,
            )
            .unwrap();
        wait_for_match(&raw, TIMEOUT).unwrap();
        raw.put(vec![0u8; 100]).wait().unwrap();
        let mut publ = EventPublisher::new(&client, true).unwrap();
        publ.wait_for_subscribers(TIMEOUT).unwrap();
        publ.publish_event(&event(1, 0)).unwrap();
        let mut got = Vec::new();
        let deadline = Instant::now() + TIMEOUT;
        while (got.is_empty() || src.stats().malformed == 0) && Instant::now() < deadline {
            src.wait(Duration::from_millis(200), &mut |inc| {
                if let Incoming::Event(e) = inc {
                    got.push(*e)
                }
            })
            .unwrap();
        }
        assert_eq!(got.len(), 1);
        assert_eq!(got[0].as_bytes(), event(1, 0).as_bytes());
        assert_eq!(src.stats().malformed, 1);
    }

    #[test]
    fn wrong_version_event_is_handed_on_for_the_sorter_to_reject() {
        let (server, client) = pair("zversion");
        let mut src = Source::new(&server, SourceOptions::default()).unwrap();
        let mut publ = EventPublisher::new(&client, true).unwrap();
        publ.wait_for_subscribers(TIMEOUT).unwrap();
        let mut e = event(1, 0);
        e.version = guvsort_proto::PROTO_VERSION + 1;
        publ.publish_event(&e).unwrap();
        let mut got = Vec::new();
        let deadline = Instant::now() + TIMEOUT;
        while got.is_empty() && Instant::now() < deadline {
            src.wait(Duration::from_millis(200), &mut |inc| {
                if let Incoming::Event(e) = inc {
                    got.push(e.validate())
                }
            })
            .unwrap();
        }
        assert_eq!(
            got,
            vec![Err(guvsort_proto::WireError::Version {
                type_name: ContourEvent::TYPE_NAME,
                got: guvsort_proto::PROTO_VERSION + 1
            })]
        );
        assert_eq!(src.stats().malformed, 0);
    }

    /// Each security setting is checked before zenoh sees it, and the error names the
    /// setting and the file; a complete identity turns into zenoh's TLS and usrpwd keys.
    #[test]
    fn security_settings_are_checked_naming_the_setting_and_file() {
        let dir = std::env::temp_dir().join(format!("guvsort-zsec-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = |name: &str, text: &str| {
            let p = dir.join(name);
            std::fs::write(&p, text).unwrap();
            p
        };
        let (ca, cert, key) = (file("ca.pem", "x"), file("c.pem", "x"), file("c.key", "x"));
        let (pw, empty) = (file("pw", "s3cret\nignored\n"), file("empty", "\n"));
        let full = crate::ZenohSecurity {
            root_ca: Some(ca.clone()),
            certificate: Some(cert.clone()),
            private_key: Some(key.clone()),
            user: Some("sorter-rtdc1".into()),
            password_file: Some(pw.clone()),
        };
        let cfg = |security: crate::ZenohSecurity, ep: &str| SessionConfig {
            listen: vec![],
            connect: vec![ep.into()],
            security,
            mode: crate::ZenohMode::Client,
        };
        let err = |sec: crate::ZenohSecurity, ep: &str| match cfg(sec, ep).to_zenoh() {
            Ok(_) => panic!("accepted"),
            Err(e) => e.to_string(),
        };
        let tls = "tls/127.0.0.1:7447";
        if !cfg!(feature = "zenoh-tls") {
            assert!(err(full, tls).contains("zenoh-tls"));
            std::fs::remove_dir_all(&dir).unwrap();
            return;
        }
        let c = cfg(full.clone(), tls).to_zenoh().unwrap();
        let get = |k: &str| c.get_json(k).unwrap();
        assert_eq!(get("transport/link/tls/enable_mtls"), "true");
        assert_eq!(
            get("transport/link/tls/connect_certificate"),
            serde_json::to_string(cert.to_str().unwrap()).unwrap()
        );
        assert_eq!(get("transport/auth/usrpwd/user"), "\"sorter-rtdc1\"");
        assert_eq!(get("transport/auth/usrpwd/password"), "\"s3cret\"");

        let gone = dir.join("no-such-ca.pem");
        let e = err(
            crate::ZenohSecurity {
                root_ca: Some(gone.clone()),
                ..full.clone()
            },
            tls,
        );
        assert!(
            e.contains("TLS root CA") && e.contains(gone.to_str().unwrap()),
            "{e}"
        );
        let e = err(
            crate::ZenohSecurity {
                private_key: None,
                ..full.clone()
            },
            tls,
        );
        assert!(
            e.contains("no private key") && e.contains(cert.to_str().unwrap()),
            "{e}"
        );
        let e = err(
            crate::ZenohSecurity {
                root_ca: None,
                ..full.clone()
            },
            tls,
        );
        assert!(e.contains("no root CA"), "{e}");
        let e = err(full.clone(), "tcp/127.0.0.1:7447");
        assert!(
            e.contains("tcp/127.0.0.1:7447") && e.contains("quic/"),
            "{e}"
        );
        // QUIC carries the same TLS settings (zenoh's QUIC link reads transport/link/tls).
        assert!(cfg(full.clone(), "quic/127.0.0.1:7447").to_zenoh().is_ok());
        let e = err(
            crate::ZenohSecurity {
                password_file: None,
                ..full.clone()
            },
            tls,
        );
        assert!(
            e.contains("sorter-rtdc1") && e.contains("no password file"),
            "{e}"
        );
        let e = err(
            crate::ZenohSecurity {
                password_file: Some(empty.clone()),
                ..full.clone()
            },
            tls,
        );
        assert!(
            e.contains(empty.to_str().unwrap()) && e.contains("empty"),
            "{e}"
        );
        // User and password without TLS (plain TCP) are allowed.
        let c = cfg(
            crate::ZenohSecurity {
                user: full.user.clone(),
                password_file: Some(pw),
                ..Default::default()
            },
            "tcp/127.0.0.1:7447",
        )
        .to_zenoh()
        .unwrap();
        assert_eq!(
            c.get_json("transport/auth/usrpwd/user").unwrap(),
            "\"sorter-rtdc1\""
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn silent_feed_returns_zero() {
        let (server, _client) = pair("zsilent");
        let mut src = Source::new(&server, SourceOptions::default()).unwrap();
        assert_eq!(
            src.wait(Duration::from_millis(20), &mut |_| panic!("nothing sent"))
                .unwrap(),
            0
        );
        assert_eq!(src.stats().silent_timeouts, 1);
    }
}
