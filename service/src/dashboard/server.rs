//! The HTTP side: one page, a JSON snapshot, and server-sent events.

use super::types::{DashboardState, DashboardUpdate, Limits, PanelDelta};
use axum::extract::State;
use axum::http::header;
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{Html, IntoResponse};
use axum::routing::get;
use axum::Router;
use crossbeam_channel::{bounded, Receiver, RecvTimeoutError, Sender, TrySendError};
use futures_util::Stream;
use std::collections::BTreeMap;
use std::convert::Infallible;
use std::future::Future;
use std::net::{Ipv4Addr, SocketAddr};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::{broadcast, watch};

const PAGE: &str = include_str!("page.html");

/// How the dashboard is served.
#[derive(Debug, Clone)]
pub struct DashboardConfig {
    /// Where to listen. Loopback (127.0.0.1:8787) unless configured: the page has no
    /// authentication, so exposing it on a network is a decision for the operator.
    pub addr: SocketAddr,
    /// Shown in the page header and title.
    pub title: String,
    /// Bounds of the kept state.
    pub limits: Limits,
    /// How often changes are pushed to the pages (coalesced in between).
    pub push_interval: Duration,
}

impl Default for DashboardConfig {
    fn default() -> Self {
        DashboardConfig {
            addr: SocketAddr::from((Ipv4Addr::LOCALHOST, 8787)),
            title: "guvsort".into(),
            limits: Limits::default(),
            push_interval: Duration::from_millis(250),
        }
    }
}

/// A dashboard failure.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DashboardError {
    #[error("dashboard: cannot listen on {addr}: {source}")]
    Bind {
        addr: SocketAddr,
        #[source]
        source: std::io::Error,
    },
    #[error("dashboard: {what}: {source}")]
    Io {
        what: &'static str,
        #[source]
        source: std::io::Error,
    },
    #[error("dashboard thread panicked")]
    Panicked,
}

/// The service's end of the feed: never blocks.
#[derive(Debug, Clone)]
pub struct DashboardSender {
    tx: Sender<DashboardUpdate>,
    dropped: Arc<AtomicU64>,
}

impl DashboardSender {
    /// Queues an update; `false` (and counted) when the feed is full.
    pub fn try_send(&self, u: DashboardUpdate) -> bool {
        match self.tx.try_send(u) {
            Ok(()) => true,
            Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
                self.dropped.fetch_add(1, Ordering::Relaxed);
                false
            }
        }
    }

    /// Updates refused so far.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
}

/// The dashboard's end of the feed.
#[derive(Debug)]
pub struct DashboardFeed {
    rx: Receiver<DashboardUpdate>,
    dropped: Arc<AtomicU64>,
}

/// A bounded feed (`capacity` updates).
pub fn dashboard_channel(capacity: usize) -> (DashboardSender, DashboardFeed) {
    let (tx, rx) = bounded(capacity.max(1));
    let dropped = Arc::new(AtomicU64::new(0));
    (
        DashboardSender {
            tx,
            dropped: dropped.clone(),
        },
        DashboardFeed { rx, dropped },
    )
}

struct Shared {
    state: DashboardState,
    /// Deltas broadcast so far; a snapshot carries it so a page skips older deltas.
    seq: u64,
}

struct App {
    shared: Mutex<Shared>,
    deltas: broadcast::Sender<Arc<str>>,
    page: String,
    stop: watch::Receiver<bool>,
}

#[derive(serde::Serialize)]
struct SnapshotMsg<'a> {
    seq: u64,
    #[serde(flatten)]
    snap: &'a super::types::Snapshot,
}

#[derive(serde::Serialize)]
struct DeltaMsg {
    seq: u64,
    feed_dropped: u64,
    ignored: u64,
    instruments: BTreeMap<String, PanelDelta>,
}

impl App {
    fn snapshot_json(shared: &Shared) -> String {
        serde_json::to_string(&SnapshotMsg {
            seq: shared.seq,
            snap: shared.state.snapshot(),
        })
        .unwrap_or_else(|e| format!("{{\"error\":\"{e}\"}}"))
    }
}

/// Reads the feed on its own thread (crossbeam blocks), applies updates, and every
/// `push_interval` broadcasts what changed. Ends when `stop` is set.
fn ingest(app: Arc<App>, feed: DashboardFeed, push_interval: Duration, stop: Arc<AtomicBool>) {
    let mut next_push = Instant::now() + push_interval;
    let mut connected = true;
    while !stop.load(Ordering::Acquire) {
        let wait = next_push.saturating_duration_since(Instant::now());
        if connected {
            match feed.rx.recv_timeout(wait) {
                Ok(u) => {
                    let mut sh = app.shared.lock().unwrap_or_else(|p| p.into_inner());
                    sh.state.apply(u);
                    // Drain what is there, bounded so a flood cannot starve the push.
                    for u in feed.rx.try_iter().take(4096) {
                        sh.state.apply(u);
                    }
                    sh.state
                        .set_feed_dropped(feed.dropped.load(Ordering::Relaxed));
                }
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => connected = false,
            }
        } else {
            std::thread::sleep(wait.min(Duration::from_millis(50)));
        }
        if Instant::now() >= next_push {
            next_push = Instant::now() + push_interval;
            let mut sh = app.shared.lock().unwrap_or_else(|p| p.into_inner());
            sh.state
                .set_feed_dropped(feed.dropped.load(Ordering::Relaxed));
            let d = sh.state.take_delta();
            if d.is_empty() {
                continue;
            }
            sh.seq += 1;
            let snap = sh.state.snapshot();
            let msg = DeltaMsg {
                seq: sh.seq,
                feed_dropped: snap.feed_dropped,
                ignored: snap.ignored,
                instruments: d,
            };
            if let Ok(s) = serde_json::to_string(&msg) {
                // No receivers is fine: nobody is looking.
                let _ = app.deltas.send(Arc::from(s));
            }
        }
    }
}

async fn page(State(app): State<Arc<App>>) -> Html<String> {
    Html(app.page.clone())
}

async fn snapshot(State(app): State<Arc<App>>) -> impl IntoResponse {
    let sh = app.shared.lock().unwrap_or_else(|p| p.into_inner());
    (
        [
            (header::CONTENT_TYPE, "application/json"),
            (header::CACHE_CONTROL, "no-store"),
        ],
        App::snapshot_json(&sh),
    )
}

async fn events(State(app): State<Arc<App>>) -> Sse<impl Stream<Item = Result<Event, Infallible>>> {
    // Subscribe and snapshot under the same lock: the first delta after the snapshot
    // is exactly the next one (no gap, no duplicate).
    let (first, rx) = {
        let sh = app.shared.lock().unwrap_or_else(|p| p.into_inner());
        (App::snapshot_json(&sh), app.deltas.subscribe())
    };
    let stop = app.stop.clone();
    let stream = futures_util::stream::unfold(
        (Some(first), rx, stop, app),
        |(first, mut rx, mut stop, app)| async move {
            if let Some(s) = first {
                return Some((
                    Ok(Event::default().event("snapshot").data(s)),
                    (None, rx, stop, app),
                ));
            }
            if *stop.borrow() {
                return None;
            }
            tokio::select! {
                r = rx.recv() => match r {
                    Ok(msg) => Some((Ok(Event::default().event("delta").data(&*msg)), (None, rx, stop, app))),
                    Err(broadcast::error::RecvError::Lagged(_)) => {
                        // Too slow a page: start it over from the current state.
                        let s = { let sh = app.shared.lock().unwrap_or_else(|p| p.into_inner()); App::snapshot_json(&sh) };
                        Some((Ok(Event::default().event("snapshot").data(s)), (None, rx, stop, app)))
                    }
                    Err(broadcast::error::RecvError::Closed) => None,
                },
                _ = stop.changed() => None,
            }
        },
    );
    Sse::new(stream).keep_alive(KeepAlive::new().interval(Duration::from_secs(10)))
}

fn html_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// Serves the dashboard on `listener` until `shutdown` completes, reading updates
/// from `feed`. Pages connected at shutdown are disconnected.
///
/// # Errors
/// [`DashboardError::Io`] if serving fails or the ingest thread cannot be spawned.
pub async fn serve_dashboard(
    listener: tokio::net::TcpListener,
    feed: DashboardFeed,
    cfg: DashboardConfig,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<(), DashboardError> {
    let (stop_tx, stop_rx) = watch::channel(false);
    // Capacity of the delta broadcast: a page that falls further behind gets a
    // fresh snapshot instead (bounded memory with slow clients).
    let (deltas, _) = broadcast::channel(64);
    let page_html = PAGE
        .replace("{{TITLE}}", &html_escape(&cfg.title))
        .replace("{{EVENTS_KEPT}}", &cfg.limits.events.to_string())
        .replace("{{HISTORY_KEPT}}", &cfg.limits.history.to_string());
    let app = Arc::new(App {
        shared: Mutex::new(Shared {
            state: DashboardState::new(cfg.limits),
            seq: 0,
        }),
        deltas,
        page: page_html,
        stop: stop_rx,
    });
    let stop_ingest = Arc::new(AtomicBool::new(false));
    let ingest_thread = {
        let (app, stop) = (app.clone(), stop_ingest.clone());
        let every = cfg.push_interval.max(Duration::from_millis(10));
        std::thread::Builder::new()
            .name("guvsort-dashboard-ingest".into())
            .spawn(move || ingest(app, feed, every, stop))
            .map_err(|source| DashboardError::Io {
                what: "spawning the ingest thread",
                source,
            })?
    };
    let router = Router::new()
        .route("/", get(page))
        .route("/api/snapshot", get(snapshot))
        .route("/api/events", get(events))
        .with_state(app);
    let served = axum::serve(listener, router)
        .with_graceful_shutdown(async move {
            shutdown.await;
            let _ = stop_tx.send(true);
        })
        .await;
    stop_ingest.store(true, Ordering::Release);
    let _ = tokio::task::spawn_blocking(move || ingest_thread.join()).await;
    served.map_err(|source| DashboardError::Io {
        what: "serving",
        source,
    })
}

/// The dashboard on its own thread with its own tokio runtime, for a caller without
/// one (or that wants it isolated from the decision path).
#[derive(Debug)]
pub struct DashboardServer {
    addr: SocketAddr,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<Result<(), DashboardError>>>,
}

impl DashboardServer {
    /// Binds `cfg.addr` (port 0: any free port, see [`local_addr`](Self::local_addr))
    /// and starts serving.
    ///
    /// # Errors
    /// [`DashboardError::Bind`] if the address is taken or not allowed;
    /// [`DashboardError::Io`] if the runtime or thread cannot be created.
    pub fn start(
        cfg: DashboardConfig,
        feed: DashboardFeed,
    ) -> Result<DashboardServer, DashboardError> {
        let std_listener =
            std::net::TcpListener::bind(cfg.addr).map_err(|source| DashboardError::Bind {
                addr: cfg.addr,
                source,
            })?;
        std_listener
            .set_nonblocking(true)
            .map_err(|source| DashboardError::Io {
                what: "configuring the socket",
                source,
            })?;
        let addr = std_listener
            .local_addr()
            .map_err(|source| DashboardError::Io {
                what: "reading the bound address",
                source,
            })?;
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .thread_name("guvsort-dashboard")
            .enable_all()
            .build()
            .map_err(|source| DashboardError::Io {
                what: "creating the tokio runtime",
                source,
            })?;
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let thread = std::thread::Builder::new()
            .name("guvsort-dashboard".into())
            .spawn(move || {
                rt.block_on(async move {
                    let listener =
                        tokio::net::TcpListener::from_std(std_listener).map_err(|source| {
                            DashboardError::Io {
                                what: "registering the socket",
                                source,
                            }
                        })?;
                    serve_dashboard(listener, feed, cfg, async move {
                        let _ = stopped.await;
                    })
                    .await
                })
            })
            .map_err(|source| DashboardError::Io {
                what: "spawning the server thread",
                source,
            })?;
        Ok(DashboardServer {
            addr,
            stop: Some(stop),
            thread: Some(thread),
        })
    }

    /// The address it listens on.
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// Stops serving (pages are disconnected) and joins the thread.
    ///
    /// # Errors
    /// What serving returned, or [`DashboardError::Panicked`].
    pub fn stop(mut self) -> Result<(), DashboardError> {
        self.shutdown()
    }

    fn shutdown(&mut self) -> Result<(), DashboardError> {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        match self.thread.take() {
            Some(t) => t.join().map_err(|_| DashboardError::Panicked)?,
            None => Ok(()),
        }
    }
}

impl Drop for DashboardServer {
    fn drop(&mut self) {
        let _ = self.shutdown();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dashboard::DashboardEvent;
    use std::io::{BufRead, BufReader, Read, Write};
    use std::net::TcpStream;

    fn request(addr: SocketAddr, path: &str) -> TcpStream {
        let mut s = TcpStream::connect(addr).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
        write!(
            s,
            "GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n"
        )
        .unwrap();
        s
    }

    fn get(addr: SocketAddr, path: &str) -> String {
        let mut out = String::new();
        request(addr, path).read_to_string(&mut out).unwrap();
        out
    }

    fn ev(i: u64) -> DashboardEvent {
        DashboardEvent {
            event_index: i,
            area_um: 120.0,
            deform_corrected: 0.012,
            ln_k: Some(-1.6),
            class: 1,
            verdict: 0,
            reason: 1,
        }
    }

    /// Page, snapshot and the event stream over real HTTP; loopback by default; a
    /// full feed refuses without blocking; stop disconnects a live stream.
    #[test]
    fn serves_page_snapshot_and_stream() {
        assert!(DashboardConfig::default().addr.ip().is_loopback());
        let (tx, feed) = dashboard_channel(8);
        let cfg = DashboardConfig {
            addr: "127.0.0.1:0".parse().unwrap(),
            title: "bench <1>".into(),
            push_interval: Duration::from_millis(20),
            ..DashboardConfig::default()
        };
        // Before the server reads: the ninth update does not fit.
        for i in 0..9 {
            let ok = tx.try_send(DashboardUpdate::Events {
                instrument: "i1".into(),
                events: vec![ev(i)],
            });
            assert_eq!(ok, i < 8);
        }
        assert_eq!(tx.dropped(), 1);
        let server = DashboardServer::start(cfg, feed).unwrap();
        let addr = server.local_addr();
        let page = get(addr, "/");
        assert!(page.starts_with("HTTP/1.1 200"), "{page:.200}");
        assert!(page.contains("bench &lt;1&gt;") && page.contains("new EventSource"));
        assert!(
            !page.contains("http://") && !page.contains("https://"),
            "no external resources"
        );
        let t0 = Instant::now();
        loop {
            let snap = get(addr, "/api/snapshot");
            if snap.contains("\"event_index\":7") && snap.contains("\"feed_dropped\":1") {
                break;
            }
            assert!(t0.elapsed() < Duration::from_secs(20), "{snap}");
            std::thread::sleep(Duration::from_millis(20));
        }
        // The stream: a snapshot first, then a delta with what was fed after it.
        let mut r = BufReader::new(request(addr, "/api/events"));
        let mut line = String::new();
        let mut seen = Vec::new();
        let mut fed = false;
        while !seen
            .iter()
            .any(|l: &String| l.contains("\"event_index\":100"))
        {
            line.clear();
            assert!(
                r.read_line(&mut line).unwrap() > 0,
                "stream ended: {seen:?}"
            );
            if line.starts_with("event: snapshot") && !fed {
                assert!(tx.try_send(DashboardUpdate::Events {
                    instrument: "i1".into(),
                    events: vec![ev(100)]
                }));
                fed = true;
            }
            seen.push(line.clone());
        }
        let delta = seen
            .iter()
            .rposition(|l| l.starts_with("event: delta"))
            .expect("delta event");
        assert!(seen[delta + 1].starts_with("data: {\"seq\":"), "{seen:?}");
        // Stopping ends the open stream instead of waiting for it.
        server.stop().unwrap();
        let mut rest = String::new();
        let _ = r.read_to_string(&mut rest);
    }
}
