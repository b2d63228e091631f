//! `guvsort bench`: measures what the sorter promises — per-event compute, end-to-end
//! latency against the bare transport, zero-loss throughput, and how fast the running
//! K converges to the batch result — and writes a report with the machine it ran on.
//!
//! Why a module and not only criterion: the latency targets are about tails (p99.9,
//! max) of the whole sort path through real transports, and the convergence target is
//! about the online statistics over a measurement; neither is a criterion mean. The
//! per-stage microbenchmarks are in `benches/pipeline.rs`.
//!
//! # What is measured, and how
//! - **Per-event compute**: [`Sorter::decide`] and [`Sorter::learn`] on simulated
//!   contours, each call timed with `Instant` into an HDR histogram (ns), after the
//!   warm-up (a prior model from a batch fit of another seed of the same scene).
//! - **End to end**: replay → serve → decision back, three threads in this process like
//!   `guvsort demo`, over iceoryx2 busy-poll, iceoryx2 event-driven and zenoh (loopback
//!   TCP, a free port per run, a unique service prefix per run). In the same run the
//!   same replay against a **bare echo** (same transport ports and wait mode, answers
//!   each event with a `SortDecision` without computing), so the service/bare ratio
//!   is of two numbers taken minutes apart on the same load.
//! - **Through a router**: the service over zenoh peer to peer (TCP), through a plain
//!   router and through the lab router (mutual TLS over QUIC, passwords, access
//!   control; `deploy/zenoh/router-lab.json5`, certificates by `make-lab-certs.sh`),
//!   each router in this process and every session its client, in turn on the same
//!   events; latency ratios to the peer-to-peer row of the same round
//!   (`GUVSORT_BENCH_ONLY=zenoh-router` runs this alone).
//! - **Throughput**: `Rate::Max` (flow control with a window of events in flight) and a
//!   paced rate sweep; a rate counts as sustained when every event got its decision and
//!   the achieved rate is within 3 % of the asked one.
//! - **Error against run time**: the [`Sorter`] driven directly by [`study::drive`]
//!   (no transport, warm-up fit and refits in line, so it is deterministic), with each
//!   mixture model, a grid of online settings, the defaults (refit on) and a periodic
//!   full batch refit as the alternative; running K per class against ground truth and
//!   against [`guvsort_core::analysis::analyze`] (same model) on the same events. The
//!   statistical floor: the bootstrap standard error of the batch K at a few event
//!   counts (the first n events resampled with replacement, the batch rerun), drawn on
//!   the error-vs-events plots; the online–batch distance is also given in its units.
//! - **Seeds**: [`study::run_seed`] over 20 seeds of every scene with both models at
//!   the default settings: how many seeds end within 2 % of the batch K, the worst
//!   seed, the agreement with the batch's classes, the events until a model change.
//! - **Profile**: when `valgrind` is on the PATH (and not `quick`), the compute loop runs
//!   once more under callgrind in a child process, and the top functions go in the
//!   report.
//!
//! Every number in the report is measured by this run; nothing is copied in.

use crate::study::{self, max_rel_err, prior_model, SeedRun, SeedSummary, StudyScene};
use anyhow::{anyhow, Context, Result};
use guvsort_core::analysis::{self, Analysis, AnalysisConfig, Role};
use guvsort_core::features::FeatureExtractor;
use guvsort_core::geometry::Point;
use guvsort_core::measurement::{Measurement, Overrides, RawMeta};
use guvsort_core::mixture::deconv::DeformObs;
use guvsort_core::mixture::model::{self as mixture_model, FitEvent, MixtureKind};
use guvsort_core::mixture::{Components, Gmm, MAX_COMPONENTS};
use guvsort_core::rng::Rng;
use guvsort_io::plot::{fmt_tick, line_plot, Series};
use guvsort_io::simulate::{self, Scene, SimMeasurement};
use guvsort_proto::{ContourEvent, ReasonCode, SortDecision, Verdict};
use guvsort_service::client::{
    self, fill_event, measurement_info, Client, ClientTransport, Rate, ReplayOptions,
};
use guvsort_service::config::{SorterConfig, TransportKind, WaitMode};
use guvsort_service::serve::{self, ServeOptions};
use guvsort_service::{monotonic_ns, Sorter};
use guvsort_transport::{DecisionSink, EventSource, Incoming, ServiceNames, TransportError};
use hdrhistogram::Histogram;
use serde::Serialize;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// `refit.nice` of the bench's sorters: the lowest priority, so that on a machine with
/// as many busy threads as cores (the bench's replayer and sorter on 2 cores) the
/// refit does not take a core from `decide` ([`guvsort_service::refit::set_nice`]).
/// Reported with the numbers.
pub const BENCH_REFIT_NICE: i32 = 19;

/// Environment variable that turns a run into the callgrind child (compute loop only).
pub const PROFILE_CHILD_ENV: &str = "GUVSORT_BENCH_PROFILE_CHILD";

/// What to run.
#[derive(Debug, Clone)]
pub struct BenchOptions {
    /// Directory of `report.md`, `report.json` and the SVG plots (created).
    pub out: PathBuf,
    /// A smoke run: fewer events, one paced rate, a small settings grid, no profile.
    pub quick: bool,
    /// Also run `scripts/peers/run_peers.sh` (dclab, dcnum, scikit-learn side by side).
    pub peers: bool,
    /// The command line, for the report.
    pub command: String,
}

/// Percentiles of a histogram (unit as the histogram's).
#[derive(Debug, Clone, Copy, Serialize, Default)]
pub struct Pcts {
    pub n: u64,
    pub p50: u64,
    pub p90: u64,
    pub p99: u64,
    pub p999: u64,
    pub max: u64,
    pub mean: f64,
}

impl Pcts {
    fn of(h: &Histogram<u64>) -> Pcts {
        if h.is_empty() {
            return Pcts::default();
        }
        Pcts {
            n: h.len(),
            p50: h.value_at_quantile(0.5),
            p90: h.value_at_quantile(0.9),
            p99: h.value_at_quantile(0.99),
            p999: h.value_at_quantile(0.999),
            max: h.max(),
            mean: h.mean(),
        }
    }
}

fn hist_ns() -> Histogram<u64> {
    Histogram::new_with_bounds(1, 60_000_000_000, 3).expect("valid histogram bounds")
}

/// Machine and run identification.
#[derive(Debug, Clone, Serialize)]
pub struct MachineInfo {
    pub nproc: usize,
    pub cpu_model: String,
    pub load_start: String,
    pub load_end: String,
    pub date_utc: String,
    pub git_rev: String,
    pub build: &'static str,
    pub command: String,
}

/// Per-event compute.
#[derive(Debug, Clone, Serialize)]
pub struct ComputeResult {
    pub scene: &'static str,
    pub events: u64,
    pub max_points: usize,
    pub mean_points: f64,
    pub decide_ns: Pcts,
    pub learn_ns: Pcts,
    pub decide_learn_ns: Pcts,
    /// Two back-to-back `Instant::now()` calls, ns (the timer's own cost, included above).
    pub timer_overhead_ns: u64,
    /// decide on synthetic ellipse contours of n points (rejected by the area gate
    /// after features and law, so this is the contour-length cost).
    pub by_length: Vec<(usize, Pcts)>,
}

/// Which transport and wait mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Tp {
    IoxBusy,
    IoxEvent,
    Zenoh,
    /// zenoh with the whole 16 KiB event struct as payload instead of the trimmed one
    /// (only in the payload comparison).
    ZenohFull,
    /// zenoh through a plain-TCP router in this process, every session a client
    /// (`deploy/zenoh/router-loopback.json5`; only in the router comparison).
    ZenohRouter,
    /// zenoh through the lab router in this process (`deploy/zenoh/router-lab.json5`:
    /// mutual TLS over QUIC, passwords, access control), with certificates made by
    /// `deploy/zenoh/make-lab-certs.sh` (only in the router comparison; feature
    /// `zenoh-tls`).
    ZenohLab,
}

impl Tp {
    pub const ALL: [Tp; 3] = [Tp::IoxBusy, Tp::IoxEvent, Tp::Zenoh];
    pub fn name(self) -> &'static str {
        match self {
            Tp::IoxBusy => "iceoryx2 busy-poll",
            Tp::IoxEvent => "iceoryx2 event",
            Tp::Zenoh => "zenoh tcp loopback",
            Tp::ZenohFull => "zenoh tcp loopback, full 16 KiB payload",
            Tp::ZenohRouter => "zenoh tcp through a router (clients)",
            Tp::ZenohLab => "zenoh mutual TLS (QUIC) through the lab router (clients, ACL)",
        }
    }
    fn is_zenoh(self) -> bool {
        matches!(
            self,
            Tp::Zenoh | Tp::ZenohFull | Tp::ZenohRouter | Tp::ZenohLab
        )
    }
}

/// The far end of a replay.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Side {
    /// `serve` with a warmed-up sorter.
    Service,
    /// An echo that answers every event without computing.
    Bare,
}

/// One replay run.
#[derive(Debug, Clone, Serialize)]
pub struct RunResult {
    pub transport: Tp,
    pub side: Side,
    pub rate: String,
    pub asked_hz: Option<f64>,
    pub sent: u64,
    pub decisions: u64,
    pub missing: u64,
    pub achieved_hz: f64,
    pub latency_us: Pcts,
}

/// A paced-rate sweep point.
#[derive(Debug, Clone, Serialize)]
pub struct SweepPoint {
    pub transport: Tp,
    pub asked_hz: f64,
    pub run: RunResult,
    pub sustained: bool,
}

/// Convergence of one setting on one scene.
#[derive(Debug, Clone, Serialize)]
pub struct ErrorCurve {
    pub scene: &'static str,
    /// Mixture model (`deconvolved` or `plain`), of the sorter and of the batch.
    pub model: &'static str,
    pub setting: String,
    pub online: bool,
    /// The sorter's default settings (with this model).
    pub default: bool,
    pub warmup: usize,
    pub alpha: f64,
    pub lambda: f64,
    /// The sorter's own refit (in line) on.
    pub refit: bool,
    pub refit_every: usize,
    pub points: Vec<ErrPoint>,
    /// Compute per event, ns: decide + learn for the online settings; for a refit, the
    /// default online decide + learn plus the refits' time spread over the events.
    pub ns_per_event: f64,
}

/// One checkpoint of an [`ErrorCurve`].
#[derive(Debug, Clone, Serialize)]
pub struct ErrPoint {
    pub events: usize,
    /// Cumulative compute time of the method up to here, ms.
    pub compute_ms: f64,
    /// max over vesicle classes of |K_running / K_batch − 1| (batch on the same events).
    pub err_batch: Option<f64>,
    /// max over vesicle classes of |K_running / K_truth − 1|.
    pub err_truth: Option<f64>,
    /// Of the events classified so far (after warm-up), share in the batch's class.
    pub agreement: Option<f64>,
    /// The bootstrap floor here (max over vesicle classes of the batch K's relative
    /// standard error), where one was computed.
    pub floor: Option<f64>,
    /// max over vesicle classes of |K_running − K_batch| / (bootstrap SE of that K).
    pub floor_units: Option<f64>,
    /// Model changes the sorter adopted so far.
    pub model_changes: u64,
    pub k_running: Vec<Option<f64>>,
    pub k_batch: Vec<Option<f64>>,
    pub k_truth: Vec<Option<f64>>,
}

/// Everything a run measured.
#[derive(Debug, Clone, Serialize)]
pub struct BenchSummary {
    pub machine: MachineInfo,
    pub quick: bool,
    pub compute: ComputeResult,
    pub e2e: Vec<RunResult>,
    pub throughput: Vec<RunResult>,
    /// Service / bare latency ratios per transport and rate from interleaved pairs.
    pub latency_pairs: Vec<PairRatios>,
    /// zenoh with trimmed (40 + 4·n bytes) vs full (16 424 bytes) event payloads, the
    /// service side, alternating: at 4000 events/s and at `max` (window 32).
    pub zenoh_payload: Vec<RunResult>,
    /// zenoh peer to peer over plain TCP, through a plain-TCP router, and through the
    /// lab router (mutual TLS over QUIC, ACL), the service side, same events, rounds
    /// in turn; with each row's latency ratio to the plain-TCP row of its round.
    pub zenoh_router: Option<RouterSection>,
    pub sweep: Vec<SweepPoint>,
    pub error: Vec<ErrorCurve>,
    /// The bootstrap floor of the batch K per scene and model.
    pub error_floor: Vec<ErrorFloor>,
    /// The live mixture over many seeds.
    pub seeds: Option<SeedSection>,
    /// The load section (100× the instrument rate).
    pub load: Option<LoadResult>,
    /// The gate: purity and yield against the rate, fire jitter and late share.
    pub gate: Option<crate::gate::GateBench>,
    pub targets: Vec<Target>,
    pub profile: Option<String>,
    pub peers: Option<String>,
    pub files: Vec<String>,
}

/// A target and whether this run met it.
#[derive(Debug, Clone, Serialize)]
pub struct Target {
    pub name: String,
    pub goal: String,
    pub measured: String,
    pub met: bool,
    pub note: String,
}

pub use crate::study::components_for;

// ---------------------------------------------------------------------------------------
// Machine info
// ---------------------------------------------------------------------------------------

fn sh(cmd: &str, args: &[&str]) -> Option<String> {
    let o = std::process::Command::new(cmd).args(args).output().ok()?;
    o.status
        .success()
        .then(|| String::from_utf8_lossy(&o.stdout).trim().to_string())
}

fn loadavg() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "unknown".into())
}

fn machine(command: &str) -> MachineInfo {
    let cpu_model = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|s| s.trim().to_string())
        })
        .unwrap_or_else(|| "unknown".into());
    MachineInfo {
        nproc: std::thread::available_parallelism().map_or(1, |n| n.get()),
        cpu_model,
        load_start: loadavg(),
        load_end: String::new(),
        date_utc: sh("date", &["-u", "+%Y-%m-%d %H:%M:%S UTC"]).unwrap_or_else(|| "unknown".into()),
        git_rev: sh("git", &["rev-parse", "--short", "HEAD"])
            .map(|r| {
                if sh("git", &["status", "--porcelain", "--untracked-files=no"])
                    .is_some_and(|s| !s.is_empty())
                {
                    format!("{r} (+ uncommitted changes)")
                } else {
                    r
                }
            })
            .unwrap_or_else(|| "unknown".into()),
        build: if cfg!(debug_assertions) {
            "debug"
        } else {
            "release"
        },
        command: command.to_string(),
    }
}

// ---------------------------------------------------------------------------------------
// Per-event compute
// ---------------------------------------------------------------------------------------

fn events_of(contours: &[Vec<Point>], measurement_id: u32) -> Vec<Box<ContourEvent>> {
    contours
        .iter()
        .map(|c| {
            let mut ev = Box::new(ContourEvent::new(measurement_id, 0, 0, 0));
            fill_event(&mut ev, c);
            ev
        })
        .collect()
}

fn warmed_sorter(scene: Scene, seed: u64) -> Result<(Sorter, SimMeasurement)> {
    let mut cfg = SorterConfig {
        instrument: "bench".into(),
        ..SorterConfig::default()
    };
    cfg.mixture.components = components_for(scene);
    cfg.policy.deadline_us = 0;
    cfg.refit.nice = BENCH_REFIT_NICE;
    let prior = prior_model(&simulate::simulate(scene, 2000, seed + 1000), &cfg)?;
    let sim = simulate::simulate(scene, 2000, seed);
    let mut s = Sorter::new(cfg, Some(prior))?;
    s.on_measurement(
        &measurement_info(1, &sim.meta, "bench"),
        &Overrides::default(),
    )?;
    Ok((s, sim))
}

/// The compute loop: `n` decide + learn calls on the mixed scene's contours (≤ 1024 points).
/// The timed decide + learn loop; its own function so that the callgrind profile
/// collects inside it only (`--toggle-collect`), not in the set-up.
#[inline(never)]
fn compute_loop(
    s: &mut Sorter,
    events: &mut [Box<ContourEvent>],
    n: u64,
    idx: &mut u64,
    h: [&mut Histogram<u64>; 3],
) -> Result<()> {
    let [hd, hl, ht] = h;
    for i in 0..n as usize {
        let k = i % events.len();
        let ev = &mut events[k];
        *idx += 1;
        ev.event_index = *idx;
        let t0 = Instant::now();
        let (d, l) = s.decide(ev, 0);
        let t1 = Instant::now();
        s.learn(l)?;
        let t2 = Instant::now();
        std::hint::black_box(d);
        let _ = hd.record(((t1 - t0).as_nanos() as u64).max(1));
        let _ = hl.record(((t2 - t1).as_nanos() as u64).max(1));
        let _ = ht.record(((t2 - t0).as_nanos() as u64).max(1));
    }
    Ok(())
}

fn measure_compute(n: u64, per_length: u64) -> Result<ComputeResult> {
    let (mut s, sim) = warmed_sorter(Scene::Mixed, 21)?;
    let contours: Vec<Vec<Point>> = sim
        .events
        .iter()
        .map(|e| e.contour.clone())
        .filter(|c| c.len() <= 1024)
        .collect();
    let mut events = events_of(&contours, 1);
    let (mut hd, mut hl, mut ht) = (hist_ns(), hist_ns(), hist_ns());
    let mut overhead = hist_ns();
    for _ in 0..10_000 {
        let a = Instant::now();
        let b = Instant::now();
        let _ = overhead.record((b - a).as_nanos() as u64 + 1);
    }
    let mut idx = 0u64;
    compute_loop(
        &mut s,
        &mut events,
        n,
        &mut idx,
        [&mut hd, &mut hl, &mut ht],
    )?;
    let mut by_length = Vec::new();
    for len in [64usize, 256, 1024] {
        let mut ev = events_of(&[simulate::ellipse_contour(len)], 1).remove(0);
        let mut h = hist_ns();
        for _ in 0..per_length {
            idx += 1;
            ev.event_index = idx;
            let t0 = Instant::now();
            let (d, l) = s.decide(&ev, 0);
            let t1 = Instant::now();
            s.learn(l)?;
            std::hint::black_box(d);
            let _ = h.record(((t1 - t0).as_nanos() as u64).max(1));
        }
        by_length.push((len, Pcts::of(&h)));
    }
    Ok(ComputeResult {
        scene: "mixed",
        events: n,
        max_points: contours.iter().map(Vec::len).max().unwrap_or(0),
        mean_points: contours.iter().map(Vec::len).sum::<usize>() as f64
            / contours.len().max(1) as f64,
        decide_ns: Pcts::of(&hd),
        learn_ns: Pcts::of(&hl),
        decide_learn_ns: Pcts::of(&ht),
        timer_overhead_ns: overhead.value_at_quantile(0.5),
        by_length,
    })
}

// ---------------------------------------------------------------------------------------
// End to end
// ---------------------------------------------------------------------------------------

static RUN: AtomicU64 = AtomicU64::new(0);

fn free_port() -> Result<u16> {
    Ok(std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port())
}

/// How the two ends of a zenoh run reach each other: the sorter listens (peer to peer)
/// or both are clients of a router opened here for the run.
#[derive(Clone, Default)]
struct Route {
    /// The sorter's endpoint (peer) or the router's (clients).
    endpoint: String,
    clients: bool,
    sorter: guvsort_transport::ZenohSecurity,
    acquisition: guvsort_transport::ZenohSecurity,
    /// Service prefix and instrument (the lab router's rules name `guvsort/rtdc1`).
    fixed_names: Option<(&'static str, &'static str)>,
    #[cfg(feature = "zenoh")]
    _router: Option<Arc<guvsort_transport::zenoh::Router>>,
}

impl Route {
    /// The sorter's listen and connect endpoints.
    fn sorter_ends(&self) -> (Vec<String>, Vec<String>) {
        let ep = vec![self.endpoint.clone()];
        if self.clients {
            (vec![], ep)
        } else {
            (ep, vec![])
        }
    }
    fn mode(&self) -> guvsort_transport::ZenohMode {
        if self.clients {
            guvsort_transport::ZenohMode::Client
        } else {
            guvsort_transport::ZenohMode::Peer
        }
    }
}

#[cfg(feature = "zenoh")]
fn deploy_zenoh() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/zenoh")
}

/// The lab CA and identities, made once per process by `make-lab-certs.sh` in a
/// temporary directory.
#[cfg(feature = "zenoh")]
fn lab_certs() -> Result<PathBuf> {
    static CERTS: std::sync::OnceLock<std::result::Result<PathBuf, String>> =
        std::sync::OnceLock::new();
    CERTS
        .get_or_init(|| {
            let dir =
                std::env::temp_dir().join(format!("guvsort-bench-lab-{}", std::process::id()));
            let script = deploy_zenoh().join("make-lab-certs.sh");
            let o = std::process::Command::new("bash")
                .arg(&script)
                .args(["-i", "rtdc1", "-r", "127.0.0.1", "-o"])
                .arg(&dir)
                .output()
                .map_err(|e| format!("{}: {e}", script.display()))?;
            if !o.status.success() {
                return Err(format!(
                    "{}: {}",
                    script.display(),
                    String::from_utf8_lossy(&o.stderr)
                ));
            }
            Ok(dir)
        })
        .clone()
        .map_err(|e| anyhow!("lab certificates: {e}"))
}

#[cfg(feature = "zenoh")]
fn free_udp_port() -> Result<u16> {
    Ok(std::net::UdpSocket::bind("127.0.0.1:0")?
        .local_addr()?
        .port())
}

/// The route of one zenoh run (a router of its own for the router rows).
fn route(tp: Tp) -> Result<Route> {
    match tp {
        Tp::Zenoh | Tp::ZenohFull => Ok(Route {
            endpoint: format!("tcp/127.0.0.1:{}", free_port()?),
            ..Route::default()
        }),
        #[cfg(feature = "zenoh")]
        Tp::ZenohRouter => {
            let endpoint = format!("tcp/127.0.0.1:{}", free_port()?);
            let listen = serde_json::to_string(&[&endpoint])?;
            let router = guvsort_transport::zenoh::Router::open(
                &deploy_zenoh().join("router-loopback.json5"),
                &[("listen/endpoints", listen.as_str())],
            )?;
            Ok(Route {
                endpoint,
                clients: true,
                _router: Some(Arc::new(router)),
                ..Route::default()
            })
        }
        #[cfg(feature = "zenoh")]
        Tp::ZenohLab => {
            let certs = lab_certs()?;
            let endpoint = format!("quic/127.0.0.1:{}", free_udp_port()?);
            let f = |name: &str| -> Result<String> {
                Ok(serde_json::to_string(
                    certs.join(name).to_str().context("certificate path")?,
                )?)
            };
            let listen = serde_json::to_string(&[&endpoint])?;
            let (ca, cert, key, dict) = (
                f("ca.pem")?,
                f("router.pem")?,
                f("router.key")?,
                f("passwords.txt")?,
            );
            let router = guvsort_transport::zenoh::Router::open(
                &deploy_zenoh().join("router-lab.json5"),
                &[
                    ("listen/endpoints", listen.as_str()),
                    ("transport/link/tls/root_ca_certificate", &ca),
                    ("transport/link/tls/listen_certificate", &cert),
                    ("transport/link/tls/listen_private_key", &key),
                    ("transport/auth/usrpwd/dictionary_file", &dict),
                ],
            )?;
            let id = |name: &str| guvsort_transport::ZenohSecurity {
                root_ca: Some(certs.join("ca.pem")),
                certificate: Some(certs.join(format!("{name}.pem"))),
                private_key: Some(certs.join(format!("{name}.key"))),
                user: Some(name.into()),
                password_file: Some(certs.join(format!("{name}.password"))),
            };
            Ok(Route {
                endpoint,
                clients: true,
                sorter: id("sorter-rtdc1"),
                acquisition: id("acquisition-rtdc1"),
                fixed_names: Some(("guvsort", "rtdc1")),
                _router: Some(Arc::new(router)),
            })
        }
        _ => Ok(Route::default()),
    }
}

/// The bare echo: the service's ports and wait, a decision per event without computing.
fn echo(
    tp: Tp,
    names: &ServiceNames,
    route: &Route,
    stop: &AtomicBool,
    ready: crossbeam_channel::Sender<()>,
) -> Result<u64, TransportError> {
    #[cfg(feature = "zenoh")]
    let mut _session = None;
    let (mut src, mut sink): (Box<dyn EventSource>, Box<dyn DecisionSink>) = match tp {
        #[cfg(feature = "iceoryx2")]
        Tp::IoxBusy | Tp::IoxEvent => {
            use guvsort_transport::iceoryx2 as iox;
            let mode = if tp == Tp::IoxBusy {
                iox::WaitMode::BusyPoll
            } else {
                iox::WaitMode::EventDriven
            };
            (
                Box::new(iox::Source::new(names, mode)?),
                Box::new(iox::Sink::new(names)?),
            )
        }
        #[cfg(feature = "zenoh")]
        Tp::Zenoh | Tp::ZenohFull | Tp::ZenohRouter | Tp::ZenohLab => {
            use guvsort_transport::zenoh as zen;
            let (listen, connect) = route.sorter_ends();
            let s = zen::Session::open(
                names,
                &zen::SessionConfig {
                    listen,
                    connect,
                    security: route.sorter.clone(),
                    mode: route.mode(),
                },
            )?;
            let src = zen::Source::new(&s, zen::SourceOptions::default())?;
            let sink = zen::Sink::new(&s, zen::SinkOptions::default())?;
            _session = Some(s);
            (Box::new(src), Box::new(sink))
        }
        #[allow(unreachable_patterns)]
        _ => {
            return Err(TransportError::Config(format!(
                "transport {} is not built in",
                tp.name()
            )))
        }
    };
    let _ = (route, ready.send(()));
    let mut n = 0u64;
    while !stop.load(Ordering::Relaxed) {
        let r = src.wait(Duration::from_millis(20), &mut |m| {
            if let Incoming::Event(ev) = m {
                let recv = monotonic_ns();
                let mut d = SortDecision::new(ev, Verdict::NoSort, ReasonCode::WARMUP);
                d.recv_ns = recv;
                d.send_ns = monotonic_ns();
                let _ = sink.send_decision(&d);
                n += 1;
            }
        });
        match r {
            Ok(_) | Err(TransportError::Interrupted) => {}
            Err(e) => return Err(e),
        }
    }
    Ok(n)
}

fn rate_label(r: Rate) -> String {
    match r {
        Rate::Hz(h) => format!("{h:.0}/s"),
        Rate::Max { window } => format!("max (window {window})"),
    }
}

/// One replay of `n` events against the service or the bare echo.
#[allow(clippy::too_many_arguments)]
fn e2e_run(
    tp: Tp,
    side: Side,
    rate: Rate,
    n: usize,
    contours: &[Vec<Point>],
    meta: &RawMeta,
    prior: &Gmm,
    components: Components,
) -> Result<RunResult> {
    e2e_run_hist(tp, side, rate, n, contours, meta, prior, components).map(|(r, _)| r)
}

/// Service / bare latency ratios of one transport and rate from interleaved blocks:
/// bare, service, bare, service, … ([`PAIRS`] pairs), one ratio per pair and percentile.
#[derive(Debug, Clone, Serialize)]
pub struct PairRatios {
    pub transport: Tp,
    pub rate: String,
    pub pairs: usize,
    /// Events per block.
    pub block_events: usize,
    /// `(median, min, max)` over the pairs of service/bare at p50, p90, p99, p99.9.
    pub p50: (f64, f64, f64),
    pub p90: (f64, f64, f64),
    pub p99: (f64, f64, f64),
    pub p999: (f64, f64, f64),
}

/// The router comparison: plain TCP peer to peer, through a router, through the lab
/// router with mutual TLS, one round after the other on the same events.
#[derive(Debug, Clone, Serialize)]
pub struct RouterSection {
    pub rounds: usize,
    pub rows: Vec<RouterRow>,
}

/// One run of the router comparison.
#[derive(Debug, Clone, Serialize)]
pub struct RouterRow {
    pub round: usize,
    pub run: RunResult,
    /// This run's p50 and p99.9 over those of the plain-TCP run of its round and rate.
    pub p50_ratio: f64,
    pub p999_ratio: f64,
}

/// Runs the router comparison: per rate and round, `Tp::Zenoh`, `Tp::ZenohRouter`
/// and (feature `zenoh-tls`) `Tp::ZenohLab`, `n` events each.
#[allow(clippy::too_many_arguments)]
fn router_section(
    quick: bool,
    contours: &[Vec<Point>],
    meta: &RawMeta,
    prior: &Gmm,
    components: Components,
    log: &mut dyn FnMut(&str),
) -> Result<RouterSection> {
    let (n, rounds, rates) = if quick {
        (2000, 1, vec![Rate::Hz(4000.0)])
    } else {
        (20_000, 2, vec![Rate::Hz(4000.0), Rate::Max { window: 32 }])
    };
    let mut tps = vec![Tp::Zenoh, Tp::ZenohRouter];
    if cfg!(feature = "zenoh-tls") {
        tps.push(Tp::ZenohLab);
    }
    let mut rows = Vec::new();
    for rate in rates {
        for round in 0..rounds {
            let mut base: Option<Pcts> = None;
            for &tp in &tps {
                log(&format!(
                    "zenoh router: {} at {}, {n} events (round {})",
                    tp.name(),
                    rate_label(rate),
                    round + 1
                ));
                let run = e2e_run(
                    tp,
                    Side::Service,
                    rate,
                    n,
                    contours,
                    meta,
                    prior,
                    components,
                )?;
                let b = *base.get_or_insert(run.latency_us);
                rows.push(RouterRow {
                    round,
                    p50_ratio: run.latency_us.p50 as f64 / b.p50.max(1) as f64,
                    p999_ratio: run.latency_us.p999 as f64 / b.p999.max(1) as f64,
                    run,
                });
            }
        }
    }
    Ok(RouterSection { rounds, rows })
}

/// The router comparison as a Markdown section.
pub fn router_md(x: &RouterSection) -> String {
    let mut r = String::new();
    let _ = writeln!(r, "## zenoh through a router: plain TCP and mutual TLS\n\nThe service, events replayed and decisions back (send → decision at the replayer, µs), over zenoh peer to peer on TCP loopback, through a plain-TCP router (`deploy/zenoh/router-loopback.json5`), and through the lab router (`deploy/zenoh/router-lab.json5`: mutual TLS over QUIC, user/password, access control; certificates by `make-lab-certs.sh`) — each router in this process, every session its client. {} round(s) per rate, the three in turn on the same events; the ratios are to the plain-TCP peer-to-peer run of the same round and rate.\n", x.rounds);
    let _ = writeln!(r, "| transport | rate | round | sent | decisions | missing | achieved /s | p50 | p90 | p99 | p99.9 | max | n | p50 ratio | p99.9 ratio |\n|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    for row in &x.rows {
        let e = &row.run;
        let _ = writeln!(
            r,
            "| {} | {} | {} | {} | {} | {} | {:.0} | {} | {:.2} | {:.2} |",
            e.transport.name(),
            e.rate,
            row.round + 1,
            e.sent,
            e.decisions,
            e.missing,
            e.achieved_hz,
            pct_row(&e.latency_us, 1.0),
            row.p50_ratio,
            row.p999_ratio
        );
    }
    r
}

/// Bare/service pairs per transport and rate row.
pub const PAIRS: usize = 5;

fn ratio_stats(mut v: Vec<f64>) -> (f64, f64, f64) {
    v.sort_by(f64::total_cmp);
    let med = if v.is_empty() {
        0.0
    } else if v.len() % 2 == 1 {
        v[v.len() / 2]
    } else {
        0.5 * (v[v.len() / 2 - 1] + v[v.len() / 2])
    };
    (
        med,
        v.first().copied().unwrap_or(0.0),
        v.last().copied().unwrap_or(0.0),
    )
}

/// The end-to-end rows of one transport and rate: [`PAIRS`] alternating bare and
/// service blocks of `n / PAIRS` events each (so that a drift of the machine's state
/// hits both sides alike), merged per side into one row each, and the ratios per pair.
#[allow(clippy::too_many_arguments)]
fn e2e_pairs(
    tp: Tp,
    rate: Rate,
    n: usize,
    contours: &[Vec<Point>],
    meta: &RawMeta,
    prior: &Gmm,
    components: Components,
) -> Result<(RunResult, RunResult, PairRatios)> {
    let block = (n / PAIRS).max(1);
    let mut merged: [Option<(RunResult, Histogram<u64>, f64)>; 2] = [None, None];
    let mut ratios: [Vec<f64>; 4] = Default::default();
    for _ in 0..PAIRS {
        let (b, bh) = e2e_run_hist(
            tp,
            Side::Bare,
            rate,
            block,
            contours,
            meta,
            prior,
            components,
        )?;
        let (sv, sh) = e2e_run_hist(
            tp,
            Side::Service,
            rate,
            block,
            contours,
            meta,
            prior,
            components,
        )?;
        for (k, f) in [
            |p: &Pcts| p.p50,
            |p: &Pcts| p.p90,
            |p: &Pcts| p.p99,
            |p: &Pcts| p.p999,
        ]
        .into_iter()
        .enumerate()
        {
            ratios[k].push(f(&sv.latency_us) as f64 / f(&b.latency_us).max(1) as f64);
        }
        for (slot, (r, h)) in merged.iter_mut().zip([(b, bh), (sv, sh)]) {
            match slot {
                None => *slot = Some((r.clone(), h, r.achieved_hz)),
                Some((acc, ah, hz)) => {
                    acc.sent += r.sent;
                    acc.decisions += r.decisions;
                    acc.missing += r.missing;
                    *hz += r.achieved_hz;
                    let _ = ah.add(&h);
                }
            }
        }
    }
    let [b, sv] = merged.map(|m| {
        let (mut r, h, hz) = m.expect("PAIRS > 0 blocks ran");
        r.latency_us = Pcts::of(&h);
        r.achieved_hz = hz / PAIRS as f64;
        r
    });
    let [p50, p90, p99, p999] = ratios.map(ratio_stats);
    Ok((
        b,
        sv,
        PairRatios {
            transport: tp,
            rate: rate_label(rate),
            pairs: PAIRS,
            block_events: block,
            p50,
            p90,
            p99,
            p999,
        },
    ))
}

/// As [`e2e_run`], with the latency histogram (µs).
#[allow(clippy::too_many_arguments)]
fn e2e_run_hist(
    tp: Tp,
    side: Side,
    rate: Rate,
    n: usize,
    contours: &[Vec<Point>],
    meta: &RawMeta,
    prior: &Gmm,
    components: Components,
) -> Result<(RunResult, Histogram<u64>)> {
    let run = RUN.fetch_add(1, Ordering::Relaxed);
    let route = if tp.is_zenoh() {
        route(tp)?
    } else {
        Route::default()
    };
    let (prefix, instrument) = match route.fixed_names {
        Some((p, i)) => (p.to_string(), i),
        None => (
            format!("guvsort-bench/p{}-r{run}", std::process::id()),
            "bench",
        ),
    };
    let names = ServiceNames::new(&prefix, instrument)?;
    let stop = Arc::new(AtomicBool::new(false));
    let (ready_tx, ready_rx) = crossbeam_channel::bounded::<()>(1);
    let server: std::thread::JoinHandle<Result<u64>> = match side {
        Side::Service => {
            let mut cfg = SorterConfig {
                instrument: instrument.into(),
                ..SorterConfig::default()
            };
            cfg.transport.service_prefix = prefix.clone();
            cfg.refit.nice = BENCH_REFIT_NICE;
            cfg.transport.reports = vec![];
            cfg.policy.deadline_us = 0;
            cfg.mixture.components = components;
            match tp {
                Tp::IoxBusy | Tp::IoxEvent => {
                    cfg.transport.input = TransportKind::Iceoryx2;
                    cfg.transport.decisions = vec![TransportKind::Iceoryx2];
                    cfg.transport.wait = if tp == Tp::IoxBusy {
                        WaitMode::Busy
                    } else {
                        WaitMode::Event
                    };
                }
                Tp::Zenoh | Tp::ZenohFull | Tp::ZenohRouter | Tp::ZenohLab => {
                    cfg.transport.input = TransportKind::Zenoh;
                    cfg.transport.decisions = vec![TransportKind::Zenoh];
                    let z = &mut cfg.zenoh;
                    (z.listen, z.connect) = route.sorter_ends();
                    if route.clients {
                        z.mode = guvsort_service::config::ZenohMode::Client;
                    }
                    let sec = route.sorter.clone();
                    (z.tls_root_ca, z.tls_certificate, z.tls_private_key) =
                        (sec.root_ca, sec.certificate, sec.private_key);
                    (z.user, z.password_file) = (sec.user, sec.password_file);
                }
            }
            let stop = Arc::clone(&stop);
            let prior = prior.clone();
            std::thread::Builder::new()
                .name("bench-serve".into())
                .spawn(move || {
                    let _ = ready_tx.send(());
                    let s = serve::serve(
                        &cfg,
                        ServeOptions {
                            stop: Some(stop),
                            prior: Some(prior),
                            ..ServeOptions::default()
                        },
                    )
                    .map_err(|e| anyhow!("serve: {e}"))?;
                    Ok(s.counters.events_in)
                })?
        }
        Side::Bare => {
            let stop = Arc::clone(&stop);
            let (names, route) = (names.clone(), route.clone());
            std::thread::Builder::new()
                .name("bench-echo".into())
                .spawn(move || {
                    echo(tp, &names, &route, &stop, ready_tx).map_err(|e| anyhow!("echo: {e}"))
                })?
        }
    };
    let _ = ready_rx.recv_timeout(Duration::from_secs(20));
    let result = (|| -> Result<client::ReplayStats> {
        let ct = if tp.is_zenoh() {
            ClientTransport::Zenoh {
                listen: vec![],
                connect: vec![route.endpoint.clone()],
                security: route.acquisition.clone(),
                mode: route.mode(),
            }
        } else {
            ClientTransport::Iceoryx2
        };
        let c = Client::open(ct, names.clone())?;
        let mut feeder = c.feeder(true)?;
        feeder.set_full_payload(tp == Tp::ZenohFull);
        let mut decisions = c.decisions()?;
        feeder.wait_for_sorter(Duration::from_secs(20))?;
        // The sorter's decision publisher is created right after its event subscriber
        // (and zenoh's subscription has to propagate): give both a moment.
        std::thread::sleep(Duration::from_millis(if tp.is_zenoh() { 500 } else { 200 }));
        let info = measurement_info(1, meta, instrument);
        let (slice, loops) = if n <= contours.len() {
            (&contours[..n], 1)
        } else {
            (contours, n.div_ceil(contours.len()))
        };
        Ok(client::replay(
            slice,
            &info,
            &mut feeder,
            &mut decisions,
            &ReplayOptions {
                rate,
                loops,
                measurement_id: 1,
                drain_timeout: Duration::from_secs(2),
            },
        )?)
    })();
    stop.store(true, Ordering::Relaxed);
    let joined = server
        .join()
        .map_err(|_| anyhow!("the {side:?} thread panicked"))?;
    let st = result?;
    joined?;
    Ok((
        RunResult {
            transport: tp,
            side,
            rate: rate_label(rate),
            asked_hz: if let Rate::Hz(h) = rate {
                Some(h)
            } else {
                None
            },
            sent: st.sent,
            decisions: st.decisions,
            missing: st.missing,
            achieved_hz: st.rate(),
            latency_us: Pcts::of(&st.latency_us),
        },
        st.latency_us,
    ))
}

// ---------------------------------------------------------------------------------------
// Load: 100× the instrument rate
// ---------------------------------------------------------------------------------------

/// Environment variable: `GUVSORT_BENCH_ONLY=load` runs only the load section (its
/// report is `load.md` / `load.json` in the output directory), `=gate` only the gate
/// section (`gate.md`, `gate.json`, `gate_quality.svg`), `=zenoh-router` only the
/// router comparison (`zenoh_router.md`, `zenoh_router.json`), for checking one alone.
pub const ONLY_ENV: &str = "GUVSORT_BENCH_ONLY";

/// The instrument's event rate the load section multiplies (RT-DC: ≈ 4000 events/s).
pub const INSTRUMENT_HZ: f64 = 4000.0;

/// One RSS sample of this process during the load run.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct RssSample {
    pub t_s: f64,
    pub rss_kib: u64,
}

/// The load section: events offered at 100× the instrument rate over iceoryx2 (busy
/// poll) into `serve` in a thread of this process, decisions back to the generator.
#[derive(Debug, Clone, Serialize)]
pub struct LoadResult {
    pub asked_hz: f64,
    /// Wall time the generator offered events.
    pub duration_s: f64,
    /// Events the generator published (its own pacing may fall short of `asked_hz`).
    pub sent: u64,
    pub offered_hz: f64,
    /// What serve took: decided + dropped (drops are counted, by reason).
    pub events_in: u64,
    pub decisions: u64,
    pub drops: u64,
    pub drops_by_reason: Vec<(String, u64)>,
    pub decisions_by_reason: Vec<(String, u64)>,
    /// Decision copies serve discarded for the generator's full decision buffer
    /// (`RECEIVER_FULL`; the decisions were made and counted).
    pub decisions_discarded: u64,
    /// Decisions the generator received.
    pub decisions_received: u64,
    /// Sent events serve never took: neither decided nor counted as a drop (must be 0).
    pub unaccounted: i64,
    /// Acquisition timestamp → decision receipt at the generator, µs.
    pub latency_us: Pcts,
    /// VmRSS at the start and end of the run, the largest sample, and VmHWM at the end
    /// (peak reset at the start through /proc/self/clear_refs when the kernel allows).
    pub rss_start_kib: u64,
    pub rss_end_kib: u64,
    pub rss_max_kib: u64,
    pub vm_hwm_kib: u64,
    pub hwm_reset: bool,
    /// VmRSS about every second.
    pub rss: Vec<RssSample>,
}

/// A `/proc/self/status` field in kB.
fn status_kib(field: &str) -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with(field))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|v| v.parse().ok())
        })
        .unwrap_or(0)
}

#[cfg(feature = "iceoryx2")]
fn load_run(
    seconds: f64,
    contours: &[Vec<Point>],
    prior: &Gmm,
    components: Components,
) -> Result<LoadResult> {
    use guvsort_transport::iceoryx2::{DecisionSubscriber, EventPublisher};
    let asked_hz = 100.0 * INSTRUMENT_HZ;
    let run = RUN.fetch_add(1, Ordering::Relaxed);
    let prefix = format!("guvsort-bench/p{}-load{run}", std::process::id());
    let names = ServiceNames::new(&prefix, "bench")?;
    // Peak RSS from here on ("5" resets VmHWM; not allowed everywhere).
    let hwm_reset = std::fs::write("/proc/self/clear_refs", "5").is_ok();
    let rss_start_kib = status_kib("VmRSS:");
    let started = Instant::now();
    let done = Arc::new(AtomicBool::new(false));
    let sampler = {
        let done = Arc::clone(&done);
        std::thread::Builder::new()
            .name("bench-rss".into())
            .spawn(move || {
                let mut v = Vec::new();
                let mut last = None::<Instant>;
                let mut max = 0;
                while !done.load(Ordering::Relaxed) {
                    let r = status_kib("VmRSS:");
                    max = max.max(r);
                    if last.is_none_or(|t| t.elapsed() >= Duration::from_secs(1)) {
                        last = Some(Instant::now());
                        v.push(RssSample {
                            t_s: started.elapsed().as_secs_f64(),
                            rss_kib: r,
                        });
                    }
                    std::thread::sleep(Duration::from_millis(100));
                }
                (v, max)
            })?
    };
    let stop = Arc::new(AtomicBool::new(false));
    let mut cfg = SorterConfig {
        instrument: "bench".into(),
        ..SorterConfig::default()
    };
    cfg.transport.service_prefix = prefix.clone();
    cfg.refit.nice = BENCH_REFIT_NICE;
    cfg.transport.reports = vec![];
    cfg.transport.input = TransportKind::Iceoryx2;
    cfg.transport.decisions = vec![TransportKind::Iceoryx2];
    cfg.transport.wait = WaitMode::Busy;
    cfg.mixture.components = components;
    let server = {
        let (stop, prior) = (Arc::clone(&stop), prior.clone());
        std::thread::Builder::new()
            .name("bench-load-serve".into())
            .spawn(move || {
                serve::serve(
                    &cfg,
                    ServeOptions {
                        stop: Some(stop),
                        prior: Some(prior),
                        ..ServeOptions::default()
                    },
                )
                .map_err(|e| anyhow!("serve: {e}"))
            })?
    };
    let gen = (|| -> Result<(u64, u64, Histogram<u64>, f64)> {
        let mut publ = EventPublisher::new(&names)?;
        let mut sub = DecisionSubscriber::new(&names)?;
        publ.wait_for_subscribers(1, Duration::from_secs(20))?;
        std::thread::sleep(Duration::from_millis(200));
        let mut events = events_of(contours, 1);
        publ.publish_measurement(&measurement_info(
            1,
            &RawMeta {
                pixel_size_um: Some(0.34),
                flow_rate_ul_s: Some(0.04),
                channel_width_um: Some(20.0),
                medium: Some("CellCarrier".into()),
                temperature_c: Some(23.0),
                ..RawMeta::default()
            },
            "bench",
        ))?;
        let mut h =
            Histogram::<u64>::new_with_bounds(1, 60_000_000, 3).expect("valid histogram bounds");
        let received = std::cell::Cell::new(0u64);
        let mut on = |d: &SortDecision| {
            received.set(received.get() + 1);
            let _ = h.record((monotonic_ns().saturating_sub(d.acq_timestamp_ns) / 1000).max(1));
        };
        let mut publish = |i: u64| {
            let ev = &mut events[(i as usize) % contours.len()];
            ev.event_index = i;
            ev.frame = i + 1;
            ev.timestamp_ns = monotonic_ns();
            publ.publish_event(ev)
        };
        // Event 0 alone, until its decision is back: serve counts losses as gaps after
        // the first event it sees, so the run starts once it has seen one.
        publish(0)?;
        let first = Instant::now() + Duration::from_secs(10);
        while received.get() == 0 && Instant::now() < first {
            sub.wait(Duration::from_millis(10), &mut on)?;
        }
        let t0 = Instant::now();
        let mut sent = 1u64;
        while t0.elapsed().as_secs_f64() < seconds {
            // Send what is due, at most 32 at a time, then look for decisions; for
            // `seconds` of wall time. A generator that cannot keep the asked rate sends
            // back to back (what it offered is `sent / duration`), without a backlog.
            let due = 1 + (t0.elapsed().as_secs_f64() * asked_hz) as u64;
            let burst = sent + 32;
            while sent < due.min(burst) {
                publish(sent)?;
                sent += 1;
            }
            sub.poll(&mut on)?;
        }
        let offered = t0.elapsed().as_secs_f64();
        let deadline = Instant::now() + Duration::from_secs(2);
        while received.get() < sent && Instant::now() < deadline {
            sub.wait(Duration::from_millis(10), &mut on)?;
        }
        Ok((sent, received.get(), h, offered))
    })();
    stop.store(true, Ordering::Relaxed);
    let summary = server
        .join()
        .map_err(|_| anyhow!("the load serve thread panicked"))?;
    done.store(true, Ordering::Relaxed);
    let (rss, rss_max_kib) = sampler
        .join()
        .map_err(|_| anyhow!("the RSS sampler panicked"))?;
    let (sent, received, h, offered_s) = gen?;
    let summary = summary?;
    let c = &summary.counters;
    let named = |counts: &[u64], names: &[(&'static str, usize)]| {
        names
            .iter()
            .filter(|(_, i)| counts[*i] > 0)
            .map(|(n, i)| (n.to_string(), counts[*i]))
            .collect::<Vec<_>>()
    };
    let drop_names: Vec<_> = guvsort_proto::DropReason::ALL
        .iter()
        .map(|r| (r.name(), r.code() as usize))
        .collect();
    let reason_names: Vec<_> = ReasonCode::ALL
        .iter()
        .map(|r| (r.name(), r.code() as usize))
        .collect();
    Ok(LoadResult {
        asked_hz,
        duration_s: offered_s,
        sent,
        offered_hz: sent as f64 / offered_s.max(1e-9),
        events_in: c.events_in,
        decisions: c.decided(),
        drops: c.dropped(),
        drops_by_reason: named(&c.drops, &drop_names),
        decisions_by_reason: named(&c.decisions, &reason_names),
        decisions_discarded: summary.decisions_discarded,
        decisions_received: received,
        unaccounted: sent as i64 - c.events_in as i64,
        latency_us: Pcts::of(&h),
        rss_start_kib,
        rss_end_kib: status_kib("VmRSS:"),
        rss_max_kib,
        vm_hwm_kib: status_kib("VmHWM:"),
        hwm_reset,
        rss,
    })
}

#[cfg(not(feature = "iceoryx2"))]
fn load_run(_: f64, _: &[Vec<Point>], _: &Gmm, _: Components) -> Result<LoadResult> {
    Err(anyhow!("the load section needs the iceoryx2 feature"))
}

/// The load section's inputs (the `mixed` scene, a prior from another seed) and run.
fn load_section(quick: bool) -> Result<LoadResult> {
    let scene = Scene::Mixed;
    let sim = simulate::simulate(scene, 2000, 5);
    let contours: Vec<Vec<Point>> = sim.events.iter().map(|e| e.contour.clone()).collect();
    let mut cfg = SorterConfig::default();
    cfg.mixture.components = components_for(scene);
    let prior = prior_model(&simulate::simulate(scene, 2000, 6), &cfg)?;
    load_run(
        if quick { 2.0 } else { 60.0 },
        &contours,
        &prior,
        cfg.mixture.components,
    )
}

fn load_md(l: &LoadResult) -> String {
    let mut r = String::new();
    let list = |v: &[(String, u64)]| {
        if v.is_empty() {
            "none".to_string()
        } else {
            v.iter()
                .map(|(k, n)| format!("{k} {n}"))
                .collect::<Vec<_>>()
                .join(", ")
        }
    };
    let _ = writeln!(r, "## Load: 100× the instrument rate\n\n{:.0} events/s asked (100 × {:.0}/s) for {:.0} s over iceoryx2 busy-poll into `serve` (a thread of this process, prior model, default 1 ms deadline); the generator publishes the events that are due, at most 32 at a time, and polls for decisions in between (when it cannot keep the asked rate it sends back to back: the offered rate below is what it achieved); event 0 goes first, alone, until its decision is back (serve counts a loss as a gap after the first event it has seen). Every event serve took is decided or counted under a drop reason; `unaccounted` is sent − taken. Latency is acquisition timestamp → decision receipt at the generator. RSS is this process's (`/proc/self/status`), sampled every 100 ms (below: about every second, or every 5 s for long runs; all in `report.json`).\n", l.asked_hz, INSTRUMENT_HZ, l.duration_s);
    let _ = writeln!(r, "| | |\n|---|---|");
    let _ = writeln!(
        r,
        "| events sent | {} ({:.0} events/s offered) |",
        l.sent, l.offered_hz
    );
    let _ = writeln!(r, "| events taken by serve | {} |", l.events_in);
    let _ = writeln!(
        r,
        "| decisions | {} ({}) |",
        l.decisions,
        list(&l.decisions_by_reason)
    );
    let _ = writeln!(r, "| drops | {} ({}) |", l.drops, list(&l.drops_by_reason));
    let _ = writeln!(r, "| unaccounted (sent − taken) | {} |", l.unaccounted);
    let _ = writeln!(r, "| decisions received by the generator | {} (copies discarded for its full buffer, RECEIVER_FULL: {}) |", l.decisions_received, l.decisions_discarded);
    let _ = writeln!(
        r,
        "| latency µs p50 / p99 / p99.9 / max | {} / {} / {} / {} |",
        l.latency_us.p50, l.latency_us.p99, l.latency_us.p999, l.latency_us.max
    );
    let _ = writeln!(
        r,
        "| peak RSS (VmHWM{}) | {:.1} MiB |",
        if l.hwm_reset {
            ", reset at the start"
        } else {
            ", process lifetime: could not be reset"
        },
        l.vm_hwm_kib as f64 / 1024.0
    );
    let _ = writeln!(
        r,
        "| RSS start / max sampled / end | {:.1} / {:.1} / {:.1} MiB |",
        l.rss_start_kib as f64 / 1024.0,
        l.rss_max_kib as f64 / 1024.0,
        l.rss_end_kib as f64 / 1024.0
    );
    let series: Vec<String> = l
        .rss
        .iter()
        .step_by(if l.rss.len() > 20 { 5 } else { 1 })
        .map(|s| format!("{:.0} s {:.1}", s.t_s, s.rss_kib as f64 / 1024.0))
        .collect();
    let _ = writeln!(r, "\nRSS over time (MiB): {}\n", series.join(", "));
    r
}

// ---------------------------------------------------------------------------------------
// Error against run time
// ---------------------------------------------------------------------------------------

struct BatchAt {
    n: usize,
    a: Option<Analysis>,
    ms: f64,
}

fn truth_for(sim: &SimMeasurement, n_total: usize, n: usize, classes: usize) -> Vec<Option<f64>> {
    let p = &sim.params;
    let soft = match p.k_after_step {
        Some(k) if n > n_total / 2 => k,
        _ => p.k_soft,
    };
    match classes {
        3 => vec![None, Some(soft), Some(p.k_stiff)],
        _ => vec![
            None,
            Some(if p.stiff_share >= 1.0 {
                p.k_stiff
            } else {
                soft
            }),
        ],
    }
}

/// A setting of the online mixture in the error section.
#[derive(Debug, Clone, Copy)]
struct Setting {
    model: MixtureKind,
    warmup: usize,
    alpha: f64,
    lambda: f64,
    refit: bool,
}

impl Setting {
    /// The sorter's defaults (`SorterConfig::default()`) with `model`.
    fn default_for(model: MixtureKind) -> Setting {
        let d = SorterConfig::default();
        Setting {
            model,
            warmup: d.warmup.events,
            alpha: d.mixture.online.alpha,
            lambda: d.mixture.online.lambda,
            refit: d.refit.enabled,
        }
    }
    fn is_default(&self) -> bool {
        let d = Setting::default_for(self.model);
        self.warmup == d.warmup
            && self.alpha == d.alpha
            && self.lambda == d.lambda
            && self.refit == d.refit
    }
    fn label(&self) -> String {
        let mut l = format!("online w{} α{} λ{}", self.warmup, self.alpha, self.lambda);
        if self.refit {
            l.push_str(" + refit");
        }
        if self.is_default() {
            l.push_str(" (default)");
        }
        l
    }
}

fn components_count(scene: Scene) -> usize {
    match components_for(scene) {
        Components::Fixed(k) => k,
        _ => 2,
    }
}

/// max over the batch's vesicle classes of |K_run − K_batch| / SE, the SE being the
/// bootstrap standard error of the batch K at these events; `None` without a floor,
/// with other classes than the batch, or without a K.
fn floor_units(k_running: &[Option<f64>], batch: &Analysis, f: &FloorPoint) -> Option<f64> {
    if k_running.len() != batch.populations.len() || f.k_se.len() != k_running.len() {
        return None;
    }
    let mut worst: Option<f64> = None;
    for (i, p) in batch.populations.iter().enumerate() {
        if p.role != Role::Vesicle {
            continue;
        }
        let (Some(k), Some(b), Some(se)) = (k_running[i], p.k_collective, f.k_se[i]) else {
            return None;
        };
        if se <= 0.0 {
            return None;
        }
        let z = (k - b).abs() / se;
        worst = Some(worst.map_or(z, |w: f64| w.max(z)));
    }
    worst
}

/// One online setting on one scene: [`study::drive`] with checkpoints every `step`
/// events, each compared with the batch of the same events.
fn online_curve(
    scene: Scene,
    sim: &SimMeasurement,
    batches: &[BatchAt],
    floor: &[FloorPoint],
    step: usize,
    s: Setting,
) -> Result<ErrorCurve> {
    let n_total = sim.events.len();
    let mut cfg = study::config(scene, s.model, s.refit);
    cfg.instrument = "bench".into();
    cfg.warmup.events = s.warmup;
    cfg.mixture.online.alpha = s.alpha;
    cfg.mixture.online.lambda = s.lambda;
    let mut points = Vec::new();
    let d = study::drive(sim, cfg, None, step, &mut |n, sorter, live, compute| {
        let batch = batches.iter().find(|x| x.n == n).and_then(|x| x.a.as_ref());
        let k_running = study::running_k(sorter);
        let k_truth = truth_for(sim, n_total, n, components_count(scene));
        let err_truth = (k_running.len() == k_truth.len())
            .then(|| {
                max_rel_err(
                    &k_running,
                    &k_truth,
                    &k_truth.iter().map(Option::is_some).collect::<Vec<_>>(),
                )
            })
            .flatten();
        let fp = floor.iter().find(|f| f.events == n);
        points.push(ErrPoint {
            events: n,
            compute_ms: compute.as_secs_f64() * 1e3,
            err_batch: batch.and_then(|a| study::err_vs_batch(&k_running, a)),
            err_truth,
            agreement: batch.and_then(|a| study::agreement(live, a, None)),
            floor: fp.and_then(|f| f.floor),
            floor_units: batch
                .zip(fp)
                .and_then(|(a, f)| floor_units(&k_running, a, f)),
            model_changes: sorter.model_changes(),
            k_batch: batch.map(study::batch_k).unwrap_or_default(),
            k_running,
            k_truth,
        });
        Ok(())
    })?;
    Ok(ErrorCurve {
        scene: scene.name(),
        model: s.model.name(),
        setting: s.label(),
        online: true,
        default: s.is_default(),
        warmup: s.warmup,
        alpha: s.alpha,
        lambda: s.lambda,
        refit: s.refit,
        refit_every: 0,
        points,
        ns_per_event: d.compute.as_nanos() as f64 / n_total as f64,
    })
}

/// The model's input for event `r` of a batch analysis (as `analyze` builds it), for
/// classifying it under another model.
fn fit_event_of(
    r: &analysis::EventResult,
    meas: &Measurement,
    acfg: &AnalysisConfig,
) -> Option<FitEvent> {
    let (m, dc, ln_k) = (r.measured?, r.deform_corrected?, r.ln_k?);
    let sd_d =
        guvsort_core::physics::resolution::deform_sd(m.area_um, meas.pixel_size_um, acfg.shape_sd);
    let obs = DeformObs::new(
        &acfg.direct_law,
        dc,
        m.area_um,
        meas.channel_width_um,
        meas.ln_scale(),
        sd_d,
    )?;
    Some(FitEvent {
        ln_k,
        censored: r
            .flags
            .contains(guvsort_core::physics::LawFlags::STIFF_CENSORED),
        obs,
    })
}

/// The alternative: a full batch refit every `every` events; between refits the last
/// refit's numbers stand (and its model classifies the new events).
#[allow(clippy::too_many_arguments)]
fn refit_curve(
    scene: Scene,
    sim: &SimMeasurement,
    meas: &Measurement,
    acfg: &AnalysisConfig,
    batches: &[BatchAt],
    floor: &[FloorPoint],
    every: usize,
    online_ns: f64,
) -> ErrorCurve {
    let n_total = sim.events.len();
    let find = |n: usize| batches.iter().find(|b| b.n == n);
    let mut points = Vec::new();
    let mut refit_ms = 0.0;
    let mut last_refit: Option<&BatchAt> = None;
    for b in batches {
        let n = b.n;
        if n % every == 0 {
            if let Some(r) = find(n) {
                refit_ms += r.ms;
                last_refit = Some(r);
            }
        }
        let k_truth = truth_for(sim, n_total, n, components_count(scene));
        let (Some(now), Some((m, ra))) = (
            b.a.as_ref(),
            last_refit.and_then(|r| r.a.as_ref().map(|a| (r.n, a))),
        ) else {
            points.push(ErrPoint {
                events: n,
                compute_ms: refit_ms + online_ns * n as f64 * 1e-6,
                err_batch: None,
                err_truth: None,
                agreement: None,
                floor: None,
                floor_units: None,
                model_changes: 0,
                k_running: vec![],
                k_batch: b.a.as_ref().map(study::batch_k).unwrap_or_default(),
                k_truth,
            });
            continue;
        };
        let k_run = study::batch_k(ra);
        let err_truth = (k_run.len() == k_truth.len())
            .then(|| {
                max_rel_err(
                    &k_run,
                    &k_truth,
                    &k_truth.iter().map(Option::is_some).collect::<Vec<_>>(),
                )
            })
            .flatten();
        let mut post = [0.0; MAX_COMPONENTS];
        let (mut agree, mut total) = (0u64, 0u64);
        for j in 0..n {
            let Some(bc) = now.per_event[j].class else {
                continue;
            };
            let rc = if j < m {
                ra.per_event[j].class
            } else {
                ra.model.as_ref().and_then(|g| {
                    fit_event_of(&now.per_event[j], meas, acfg)
                        .map(|fe| mixture_model::classify(acfg.mixture, g, &fe, &mut post))
                })
            };
            if let Some(rc) = rc {
                total += 1;
                agree += u64::from(rc == bc);
            }
        }
        let fp = floor.iter().find(|f| f.events == n);
        points.push(ErrPoint {
            events: n,
            compute_ms: refit_ms + online_ns * n as f64 * 1e-6,
            err_batch: study::err_vs_batch(&k_run, now),
            err_truth,
            agreement: (total > 0).then(|| agree as f64 / total as f64),
            floor: fp.and_then(|f| f.floor),
            floor_units: fp.and_then(|f| floor_units(&k_run, now, f)),
            model_changes: 0,
            k_running: k_run,
            k_batch: study::batch_k(now),
            k_truth,
        });
    }
    let total_refit_ms: f64 = batches
        .iter()
        .filter(|b| b.n % every == 0)
        .map(|b| b.ms)
        .sum();
    ErrorCurve {
        scene: scene.name(),
        model: acfg.mixture.name(),
        setting: format!("batch refit every {every}"),
        online: false,
        default: false,
        warmup: every,
        alpha: f64::NAN,
        lambda: f64::NAN,
        refit: false,
        refit_every: every,
        points,
        ns_per_event: online_ns + total_refit_ms * 1e6 / n_total as f64,
    }
}

/// `f` over `items` on every core (the order of the results is the items'): for the
/// untimed, independent parts (bootstrap resamples, seeds).
fn par_map<T: Sync, R: Send>(items: &[T], f: impl Fn(&T) -> R + Sync) -> Vec<R> {
    let threads = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(items.len())
        .max(1);
    let next = std::sync::atomic::AtomicUsize::new(0);
    let out: std::sync::Mutex<Vec<Option<R>>> =
        std::sync::Mutex::new((0..items.len()).map(|_| None).collect());
    std::thread::scope(|sc| {
        for _ in 0..threads {
            sc.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some(item) = items.get(i) else {
                    break;
                };
                let r = f(item);
                out.lock().unwrap_or_else(|e| e.into_inner())[i] = Some(r);
            });
        }
    });
    out.into_inner()
        .unwrap_or_else(|e| e.into_inner())
        .into_iter()
        .map(|r| r.expect("every item was mapped"))
        .collect()
}

/// The statistical floor at `n` events: the bootstrap standard error of the batch K
/// (the first `n` events resampled with replacement, the whole batch method rerun on
/// each resample).
#[derive(Debug, Clone, Serialize)]
pub struct FloorPoint {
    pub events: usize,
    pub resamples: usize,
    /// Resamples whose batch gave the same number of classes and a K for each class
    /// that has one in the batch of the `n` events (the others are left out).
    pub used: usize,
    /// Bootstrap standard error of each class's batch K, N/m: half the central
    /// 68.3 % range of the resampled K (the sd for a normal spread, but not inflated
    /// by the few resamples whose fit lands in another decomposition); `None`: the
    /// class has no K.
    pub k_se: Vec<Option<f64>>,
    /// The plain sd of the resampled K, N/m.
    pub k_sd: Vec<Option<f64>>,
    /// k_se / batch K per class.
    pub rel_se: Vec<Option<f64>>,
    /// max over vesicle classes of rel_se: the floor drawn on the error plot.
    pub floor: Option<f64>,
}

/// The bootstrap floors of one scene and model.
#[derive(Debug, Clone, Serialize)]
pub struct ErrorFloor {
    pub scene: &'static str,
    pub model: &'static str,
    pub points: Vec<FloorPoint>,
}

/// The q-quantile of sorted values, linear between order statistics.
fn quantile_sorted(v: &[f64], q: f64) -> f64 {
    let h = q * (v.len() - 1) as f64;
    let (lo, hi) = (h.floor() as usize, h.ceil() as usize);
    v[lo] + (h - lo as f64) * (v[hi] - v[lo])
}

fn bootstrap_floor(
    feats: &[Result<analysis::Measured, guvsort_core::features::ContourError>],
    meas: &Measurement,
    acfg: &AnalysisConfig,
    batch: &Analysis,
    n: usize,
    resamples: usize,
    seed: u64,
) -> FloorPoint {
    let ids: Vec<u64> = (0..resamples as u64).collect();
    let classes = batch.populations.len();
    let ks: Vec<Option<Vec<Option<f64>>>> = par_map(&ids, |&b| {
        let mut rng = Rng::new(seed ^ (n as u64).rotate_left(32) ^ b.wrapping_mul(0x9E37_79B9));
        let sample: Vec<_> = (0..n)
            .map(|_| feats[rng.below(n as u64) as usize])
            .collect();
        let a = analysis::analyze(&sample, meas, acfg).ok()?;
        let k = study::batch_k(&a);
        (k.len() == classes).then_some(k)
    });
    let base = study::batch_k(batch);
    let vesicle = study::vesicle_classes(batch);
    let used: Vec<&Vec<Option<f64>>> = ks
        .iter()
        .flatten()
        .filter(|k| k.iter().zip(&base).all(|(k, b)| b.is_none() || k.is_some()))
        .collect();
    let values = |c: usize| -> Option<Vec<f64>> {
        base[c]?;
        let mut v: Vec<f64> = used.iter().filter_map(|k| k[c]).collect();
        v.sort_by(f64::total_cmp);
        (v.len() >= 2).then_some(v)
    };
    let k_se: Vec<Option<f64>> = (0..classes)
        .map(|c| {
            let v = values(c)?;
            Some(0.5 * (quantile_sorted(&v, 0.841_344_7) - quantile_sorted(&v, 0.158_655_3)))
        })
        .collect();
    let k_sd: Vec<Option<f64>> = (0..classes)
        .map(|c| {
            let v = values(c)?;
            let m = v.iter().sum::<f64>() / v.len() as f64;
            Some((v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt())
        })
        .collect();
    let rel_se: Vec<Option<f64>> = k_se
        .iter()
        .zip(&base)
        .map(|(s, b)| Some(s.as_ref()? / b.as_ref()?))
        .collect();
    let floor = rel_se
        .iter()
        .zip(&vesicle)
        .filter(|(_, v)| **v)
        .map(|(r, _)| *r)
        .try_fold(None, |w: Option<f64>, r| {
            r.map(|r| Some(w.map_or(r, |w| w.max(r))))
        })
        .flatten();
    FloorPoint {
        events: n,
        resamples,
        used: used.len(),
        k_se,
        k_sd,
        rel_se,
        floor,
    }
}

/// The error section: for `dopc`, `mixed` and `drift` and both mixture models, the
/// online settings, the batch-refit alternative and the bootstrap floor.
fn error_runs(
    quick: bool,
    log: &mut dyn FnMut(&str),
) -> Result<(Vec<ErrorCurve>, Vec<ErrorFloor>)> {
    let (n, step) = if quick { (1200, 200) } else { (4000, 250) };
    // The floor: a handful of checkpoints, a bounded number of resamples.
    let (floor_at, resamples): (&[usize], usize) = if quick {
        (&[600], 4)
    } else {
        (&[500, 1000, 2000, 4000], 60)
    };
    let models = [MixtureKind::Deconvolved, MixtureKind::Plain];
    let mut out = Vec::new();
    let mut floors = Vec::new();
    for scene in [Scene::Dopc, Scene::Mixed, Scene::Drift] {
        let sim = simulate::simulate(scene, n, 11);
        let (meas, feats) = study::features(&sim)?;
        for model in models {
            log(&format!(
                "error vs run time: scene {scene}, {} mixture, {n} events",
                model.name()
            ));
            let default = Setting::default_for(model);
            let mut settings = vec![default];
            if quick {
                settings.push(Setting {
                    warmup: 200,
                    refit: false,
                    ..default
                });
            } else {
                for w in [200, 500, 1000] {
                    for a in [0.6, 1.0] {
                        for l in [0.0, 0.002, 0.01] {
                            settings.push(Setting {
                                model,
                                warmup: w,
                                alpha: a,
                                lambda: l,
                                refit: false,
                            });
                        }
                    }
                }
            }
            let refits: &[usize] = if quick { &[400] } else { &[500, 1000] };
            let acfg = study::batch_config(&study::config(scene, model, true));
            let mut batches = Vec::new();
            let mut fx = FeatureExtractor::new();
            let mut cps: Vec<usize> = (1..=n / step).map(|k| k * step).collect();
            if cps.last() != Some(&n) {
                cps.push(n);
            }
            for &m in &cps {
                // A refit redoes features too: what a periodic refit of the recorded
                // contours costs.
                let t = Instant::now();
                let f: Vec<_> = sim.events[..m]
                    .iter()
                    .map(|e| {
                        fx.compute(&e.contour, meas.pixel_size_um)
                            .map(|f| analysis::Measured::from(&f))
                    })
                    .collect();
                let a = analysis::analyze(&f, &meas, &acfg).ok();
                batches.push(BatchAt {
                    n: m,
                    a,
                    ms: t.elapsed().as_secs_f64() * 1e3,
                });
            }
            let t = Instant::now();
            let floor: Vec<FloorPoint> = floor_at
                .iter()
                .filter_map(|&m| {
                    let b = batches.iter().find(|b| b.n == m)?.a.as_ref()?;
                    Some(bootstrap_floor(
                        &feats[..m],
                        &meas,
                        &acfg,
                        b,
                        m,
                        resamples,
                        17,
                    ))
                })
                .collect();
            log(&format!(
                "  bootstrap floor: {resamples} resamples at {floor_at:?} events, {:.1} s",
                t.elapsed().as_secs_f64()
            ));
            let mut default_ns = None;
            for s in &settings {
                let c = online_curve(scene, &sim, &batches, &floor, step, *s)?;
                if s.is_default() {
                    default_ns = Some(c.ns_per_event);
                }
                out.push(c);
            }
            let online_ns =
                default_ns.unwrap_or_else(|| out.last().map_or(0.0, |c| c.ns_per_event));
            for &r in refits {
                out.push(refit_curve(
                    scene, &sim, &meas, &acfg, &batches, &floor, r, online_ns,
                ));
            }
            floors.push(ErrorFloor {
                scene: scene.name(),
                model: model.name(),
                points: floor,
            });
        }
    }
    Ok((out, floors))
}

// ---------------------------------------------------------------------------------------
// Seeds
// ---------------------------------------------------------------------------------------

/// The live mixture over many seeds ([`crate::study`]): every scene, both mixture
/// models, default settings (in-line warm-up and refit), against the batch of the
/// same events.
#[derive(Debug, Clone, Serialize)]
pub struct SeedSection {
    pub seeds: u64,
    pub events: usize,
    pub summaries: Vec<SeedSummary>,
    pub runs: Vec<SeedRun>,
    /// Wall time of the section, s (seeds run on every core).
    pub wall_s: f64,
}

fn seed_section(quick: bool, log: &mut dyn FnMut(&str)) -> Result<SeedSection> {
    let mixed10 = StudyScene {
        scene: Scene::Mixed,
        unsteady_fraction: Some(0.10),
    };
    let (seeds, n, scenes) = if quick {
        (2u64, 800usize, vec![StudyScene::plain(Scene::Mixed)])
    } else {
        (
            20,
            2000,
            vec![
                StudyScene::plain(Scene::Mixed),
                StudyScene::plain(Scene::Dopc),
                StudyScene::plain(Scene::SmChol),
                StudyScene::plain(Scene::Drift),
                mixed10,
            ],
        )
    };
    let t0 = Instant::now();
    let ids: Vec<u64> = (0..seeds).collect();
    let (mut summaries, mut all) = (Vec::new(), Vec::new());
    for sc in scenes {
        for model in [MixtureKind::Deconvolved, MixtureKind::Plain] {
            let t = Instant::now();
            let runs = par_map(&ids, |&seed| {
                study::run_seed(sc, seed, n, study::config(sc.scene, model, true))
            })
            .into_iter()
            .collect::<Result<Vec<_>>>()?;
            if let Some(s) = study::summarise(&runs) {
                log(&format!(
                    "seeds: {} {}: {}/{} within 2 %, worst seed {:?} ({}), {:.1} s",
                    s.scene,
                    s.model,
                    s.within_2pct,
                    s.seeds,
                    s.worst_seed,
                    s.worst_err
                        .map_or("no K".into(), |e| format!("{:.2} %", 100.0 * e)),
                    t.elapsed().as_secs_f64()
                ));
                summaries.push(s);
            }
            all.extend(runs);
        }
    }
    Ok(SeedSection {
        seeds,
        events: n,
        summaries,
        runs: all,
        wall_s: t0.elapsed().as_secs_f64(),
    })
}

// ---------------------------------------------------------------------------------------
// Profile
// ---------------------------------------------------------------------------------------

/// The callgrind child's work: the compute loop only.
fn profile_child() -> Result<()> {
    let r = measure_compute(30_000, 0)?;
    eprintln!(
        "profile child: {} events, decide p50 {} ns",
        r.events, r.decide_ns.p50
    );
    Ok(())
}

fn profile(out: &Path) -> Option<String> {
    sh("valgrind", &["--version"])?;
    let exe = std::env::current_exe().ok()?;
    let file = out.join("callgrind.out");
    let args: Vec<String> = std::env::args().skip(1).collect();
    let st = std::process::Command::new("valgrind")
        .arg("--tool=callgrind")
        .arg("--collect-atstart=no")
        .arg("--toggle-collect=*compute_loop*")
        .arg(format!("--callgrind-out-file={}", file.display()))
        .arg(&exe)
        .args(&args)
        .env(PROFILE_CHILD_ENV, "1")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .status()
        .ok()?;
    if !st.success() {
        return None;
    }
    let text = sh(
        "callgrind_annotate",
        &["--inclusive=no", &file.display().to_string()],
    )?;
    let _ = std::fs::remove_file(&file);
    // Keep the totals line and the top 20 functions.
    let mut lines = Vec::new();
    let mut in_table = false;
    for l in text.lines() {
        if l.contains("PROGRAM TOTALS") {
            lines.push(l.trim().to_string());
        }
        if l.contains("file:function") {
            in_table = true;
            continue;
        }
        if in_table && l.trim().starts_with(|c: char| c.is_ascii_digit()) {
            let mut t = l.trim().to_string();
            if t.len() > 180 {
                t.truncate(180);
                t.push('…');
            }
            lines.push(t);
            if lines.len() >= 21 {
                break;
            }
        }
    }
    Some(lines.join("\n"))
}

// ---------------------------------------------------------------------------------------
// Peers
// ---------------------------------------------------------------------------------------

fn peers(out: &Path, log: &mut dyn FnMut(&str)) -> Option<String> {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/peers/run_peers.sh");
    let exe = std::env::current_exe().ok()?;
    // The guvsort binary next to this executable (examples live one directory down).
    let bin = [
        exe.parent().map(|p| p.join("guvsort")),
        exe.parent()
            .and_then(Path::parent)
            .map(|p| p.join("guvsort")),
    ]
    .into_iter()
    .flatten()
    .find(|p| p.is_file())?;
    let md = out.join("peers.md");
    log(&format!(
        "peers: {} {} {}",
        script.display(),
        bin.display(),
        md.display()
    ));
    let st = std::process::Command::new("bash")
        .arg(&script)
        .arg(&bin)
        .arg(&md)
        .status()
        .ok()?;
    if !st.success() {
        return Some(format!(
            "`scripts/peers/run_peers.sh` failed (exit {:?}); see its output.",
            st.code()
        ));
    }
    std::fs::read_to_string(&md).ok()
}

// ---------------------------------------------------------------------------------------
// The run
// ---------------------------------------------------------------------------------------

/// The measurement the live sections replay: a `mixed` scene (2000 events quick, else
/// 4000; seed 5), its contours, the default sorter config for it, and a prior fitted on
/// another seed (6).
fn replayed_scene(quick: bool) -> Result<(SimMeasurement, Vec<Vec<Point>>, SorterConfig, Gmm)> {
    let scene = Scene::Mixed;
    let sim = simulate::simulate(scene, if quick { 2000 } else { 4000 }, 5);
    let contours: Vec<Vec<Point>> = sim.events.iter().map(|e| e.contour.clone()).collect();
    let mut cfg = SorterConfig::default();
    cfg.mixture.components = components_for(scene);
    let prior = prior_model(&simulate::simulate(scene, 2000, 6), &cfg)?;
    Ok((sim, contours, cfg, prior))
}

/// Runs the benchmark and writes `report.md`, `report.json` and the plots into
/// `opts.out`.
///
/// # Errors
/// A transport that cannot be set up, a failed analysis, or an unwritable directory.
pub fn run(opts: &BenchOptions) -> Result<BenchSummary> {
    if std::env::var_os(PROFILE_CHILD_ENV).is_some() {
        profile_child()?;
        std::process::exit(0);
    }
    std::fs::create_dir_all(&opts.out)
        .with_context(|| format!("creating {}", opts.out.display()))?;
    let started = Instant::now();
    let mut log = |m: &str| {
        eprintln!(
            "guvsort bench [{:.0} s]: {m}",
            started.elapsed().as_secs_f64()
        );
    };
    if std::env::var(ONLY_ENV).is_ok_and(|v| v == "load") {
        log(&format!(
            "{ONLY_ENV}=load: only the load section, {} s",
            if opts.quick { 2 } else { 60 }
        ));
        let l = load_section(opts.quick)?;
        std::fs::write(opts.out.join("load.md"), load_md(&l))?;
        std::fs::write(
            opts.out.join("load.json"),
            serde_json::to_string_pretty(&l)?,
        )?;
        eprint!("{}", load_md(&l));
        std::process::exit(0);
    }
    if std::env::var(ONLY_ENV).is_ok_and(|v| v == "gate") {
        log(&format!("{ONLY_ENV}=gate: only the gate section"));
        let g = crate::gate::gate_bench(opts.quick, &mut log)?;
        std::fs::write(opts.out.join("gate.md"), crate::gate::gate_md(&g))?;
        std::fs::write(
            opts.out.join("gate_quality.svg"),
            crate::gate::gate_plot(&g),
        )?;
        std::fs::write(
            opts.out.join("gate.json"),
            serde_json::to_string_pretty(&g)?,
        )?;
        eprint!("{}", crate::gate::gate_md(&g));
        std::process::exit(0);
    }
    let mut machine = machine(&opts.command);
    let q = opts.quick;
    if std::env::var(ONLY_ENV).is_ok_and(|v| v == "zenoh-router") {
        log(&format!(
            "{ONLY_ENV}=zenoh-router: only the router comparison"
        ));
        let (sim, contours, cfg, prior) = replayed_scene(q)?;
        let x = router_section(
            q,
            &contours,
            &sim.meta,
            &prior,
            cfg.mixture.components,
            &mut log,
        )?;
        machine.load_end = loadavg();
        let md = format!(
            "load {} → {}, {} build, git {}\n\n{}",
            machine.load_start,
            machine.load_end,
            machine.build,
            machine.git_rev,
            router_md(&x)
        );
        std::fs::write(opts.out.join("zenoh_router.md"), &md)?;
        std::fs::write(
            opts.out.join("zenoh_router.json"),
            serde_json::to_string_pretty(
                &serde_json::json!({ "machine": machine, "zenoh_router": x }),
            )?,
        )?;
        eprint!("{md}");
        std::process::exit(0);
    }

    log("per-event compute");
    let compute = measure_compute(
        if q { 20_000 } else { 200_000 },
        if q { 2_000 } else { 20_000 },
    )?;

    let (sim, contours, cfg, prior) = replayed_scene(q)?;

    let rates: Vec<(Rate, usize)> = if q {
        vec![(Rate::Hz(4000.0), 2000)]
    } else {
        vec![
            (Rate::Hz(4000.0), 20_000),
            (Rate::Hz(40_000.0), 100_000),
            (Rate::Max { window: 32 }, 100_000),
        ]
    };
    let (mut e2e, mut latency_pairs) = (Vec::new(), Vec::new());
    for &(rate, n) in &rates {
        for tp in Tp::ALL {
            log(&format!(
                "end to end: {} at {}, {PAIRS} alternating bare/service pairs of {} events",
                tp.name(),
                rate_label(rate),
                n / PAIRS
            ));
            let (b, sv, ratios) = e2e_pairs(
                tp,
                rate,
                n,
                &contours,
                &sim.meta,
                &prior,
                cfg.mixture.components,
            )?;
            e2e.push(b);
            e2e.push(sv);
            latency_pairs.push(ratios);
        }
    }

    let mut throughput = Vec::new();
    let windows: &[usize] = if q { &[32] } else { &[1, 8, 32, 100] };
    for tp in Tp::ALL {
        for &w in windows {
            let n = if q { 2000 } else { 100_000 };
            log(&format!("throughput: {} window {w}", tp.name()));
            throughput.push(e2e_run(
                tp,
                Side::Service,
                Rate::Max { window: w },
                n,
                &contours,
                &sim.meta,
                &prior,
                cfg.mixture.components,
            )?);
        }
    }

    let mut zenoh_payload = Vec::new();
    if cfg!(feature = "zenoh") {
        let n = if q { 2000 } else { 20_000 };
        for rate in [Rate::Hz(4000.0), Rate::Max { window: 32 }] {
            for tp in [Tp::Zenoh, Tp::ZenohFull, Tp::Zenoh, Tp::ZenohFull] {
                log(&format!(
                    "zenoh payload: {} at {}, {n} events",
                    tp.name(),
                    rate_label(rate)
                ));
                zenoh_payload.push(e2e_run(
                    tp,
                    Side::Service,
                    rate,
                    n,
                    &contours,
                    &sim.meta,
                    &prior,
                    cfg.mixture.components,
                )?);
            }
        }
    }

    let zenoh_router = if cfg!(feature = "zenoh") {
        Some(router_section(
            q,
            &contours,
            &sim.meta,
            &prior,
            cfg.mixture.components,
            &mut log,
        )?)
    } else {
        None
    };

    let mut sweep = Vec::new();
    if !q {
        for tp in Tp::ALL {
            let mut fails = 0;
            for hz in [
                4_000.0, 10_000.0, 20_000.0, 40_000.0, 70_000.0, 100_000.0, 150_000.0, 200_000.0,
            ] {
                let n = ((hz * 1.0) as usize).clamp(8_000, 100_000);
                log(&format!("rate sweep: {} at {hz:.0}/s", tp.name()));
                let run = e2e_run(
                    tp,
                    Side::Service,
                    Rate::Hz(hz),
                    n,
                    &contours,
                    &sim.meta,
                    &prior,
                    cfg.mixture.components,
                )?;
                let sustained = run.missing == 0 && run.achieved_hz >= 0.97 * hz;
                fails = if sustained { 0 } else { fails + 1 };
                sweep.push(SweepPoint {
                    transport: tp,
                    asked_hz: hz,
                    run,
                    sustained,
                });
                if fails >= 2 {
                    break;
                }
            }
        }
    }

    let (error, error_floor) = error_runs(q, &mut log)?;
    let seeds = Some(seed_section(q, &mut log)?);

    log(&format!(
        "load: {:.0} events/s for {} s",
        100.0 * INSTRUMENT_HZ,
        if q { 2 } else { 60 }
    ));
    let load = Some(load_section(q)?);
    let gate = Some(crate::gate::gate_bench(q, &mut log)?);

    let profile = if q {
        None
    } else {
        log("profile: callgrind on the compute loop");
        profile(&opts.out)
    };
    let peers = if opts.peers {
        peers(&opts.out, &mut log)
    } else {
        None
    };
    machine.load_end = loadavg();

    let mut summary = BenchSummary {
        machine,
        quick: q,
        compute,
        e2e,
        throughput,
        latency_pairs,
        zenoh_payload,
        zenoh_router,
        sweep,
        error,
        error_floor,
        seeds,
        load,
        gate,
        targets: vec![],
        profile,
        peers,
        files: vec![],
    };
    summary.targets = targets(&summary);
    summary.files = write_plots(&summary, &opts.out)?;
    std::fs::write(opts.out.join("report.md"), report_md(&summary))?;
    std::fs::write(
        opts.out.join("report.json"),
        serde_json::to_string_pretty(&summary)?,
    )?;
    Ok(summary)
}

fn find_e2e(s: &BenchSummary, tp: Tp, side: Side, rate: &str) -> Option<RunResult> {
    s.e2e
        .iter()
        .find(|r| r.transport == tp && r.side == side && r.rate == rate)
        .cloned()
}

/// Highest zero-loss rate per transport: the best of the `max` runs and of the
/// sustained sweep points.
pub fn max_zero_loss(s: &BenchSummary, tp: Tp) -> Option<f64> {
    let a = s
        .throughput
        .iter()
        .filter(|r| r.transport == tp && r.missing == 0 && r.sent > 0)
        .map(|r| r.achieved_hz);
    let b = s
        .sweep
        .iter()
        .filter(|p| p.transport == tp && p.sustained)
        .map(|p| p.run.achieved_hz);
    a.chain(b)
        .fold(None, |m: Option<f64>, v| Some(m.map_or(v, |m| m.max(v))))
}

fn err_at(c: &ErrorCurve, n: usize) -> Option<f64> {
    c.points
        .iter()
        .find(|p| p.events == n)
        .and_then(|p| p.err_batch)
}

fn targets(s: &BenchSummary) -> Vec<Target> {
    let mut t = Vec::new();
    let load: f64 = s
        .machine
        .load_start
        .split_whitespace()
        .next()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0.0);
    let nproc = s.machine.nproc;
    let overloaded = load > nproc as f64;
    let sched = |what: &str| {
        if overloaded {
            format!("load {load:.1} on {nproc} cores at the start: {what} time-sliced with other processes, so tails are scheduler quanta (ms), not this code")
        } else {
            String::new()
        }
    };
    let c = &s.compute.decide_learn_ns;
    let p = c.p999;
    let mut note = if p >= 5_000 && c.p99 < 5_000 {
        let why = if overloaded {
            sched("the timing thread is")
        } else {
            format!("load {load:.1} on {nproc} cores at the start, other tenants' time-slices")
        };
        format!(
            "p99 {:.2} µs meets it; the 0.1 % above is descheduling ({why})",
            c.p99 as f64 / 1e3
        )
    } else {
        String::new()
    };
    // The goal covers contours up to 1024 points: the longest synthetic contour
    // measured (decide alone, so a lower bound of decide + learn) counts too.
    let longest = s
        .compute
        .by_length
        .iter()
        .filter(|(n, _)| *n <= 1024)
        .max_by_key(|(n, _)| *n);
    let mut measured = format!(
        "scene contours (≤ {} points): p99.9 {:.2} µs (decide alone {:.2} µs)",
        s.compute.max_points,
        p as f64 / 1e3,
        s.compute.decide_ns.p999 as f64 / 1e3
    );
    let mut met = p < 5_000;
    if let Some((n, q)) = longest {
        let _ = write!(
            measured,
            "; {n}-point contour: decide p50 {:.2} µs, p99.9 {:.2} µs",
            q.p50 as f64 / 1e3,
            q.p999 as f64 / 1e3
        );
        if q.p999 >= 5_000 {
            met = false;
            let sep = if note.is_empty() { "" } else { "; " };
            let _ = write!(note, "{sep}missed for the {n}-point contour by {:.1}× at p99.9 ({:.1}× at p50): features are linear in the point count, {:.1} ns per point at p50 here (the convex hull from per-column extremes, filtered against chords eight at a time, no sort); vesicle contours at RT-DC resolution have 60–200 points", q.p999 as f64 / 5_000.0, q.p50 as f64 / 5_000.0, q.p50 as f64 / *n as f64);
        }
    }
    t.push(Target {
        name: "per-event compute".into(),
        goal: "decide + learn p99.9 < 5 µs (contours ≤ 1024 points)".into(),
        measured,
        met,
        note,
    });
    let rate = s
        .e2e
        .iter()
        .find(|r| r.transport == Tp::IoxBusy)
        .map(|r| r.rate.clone())
        .unwrap_or_default();
    let rate = if s.e2e.iter().any(|r| r.rate == "40000/s") {
        "40000/s".to_string()
    } else {
        rate
    };
    if let (Some(sv), Some(bare)) = (
        find_e2e(s, Tp::IoxBusy, Side::Service, &rate),
        find_e2e(s, Tp::IoxBusy, Side::Bare, &rate),
    ) {
        let merged = sv.latency_us.p999 as f64 / bare.latency_us.p999.max(1) as f64;
        // The median over the interleaved pairs is the judged ratio: it is what a
        // drift of the machine's state between blocks moves least.
        let pairs = s
            .latency_pairs
            .iter()
            .find(|x| x.transport == Tp::IoxBusy && x.rate == rate);
        let ratio = pairs.map_or(merged, |x| x.p999.0);
        let mut measured = format!(
            "merged blocks: service {} µs, bare {} µs ({merged:.2} ×)",
            sv.latency_us.p999, bare.latency_us.p999
        );
        if let Some(x) = pairs {
            let _ = write!(
                measured,
                "; per pair: median {:.2} × (min {:.2}, max {:.2}) over {} pairs",
                x.p999.0, x.p999.1, x.p999.2, x.pairs
            );
        }
        t.push(Target {
            name: "iceoryx2 busy-poll tail".into(),
            goal: format!(
                "service p99.9 ≤ 2 × bare p99.9 (at {rate}; median over the interleaved pairs)"
            ),
            measured,
            met: ratio <= 2.0,
            note: sched("the spinning replayer and sorter threads are"),
        });
    }
    let best = max_zero_loss(s, Tp::IoxBusy).unwrap_or(0.0);
    t.push(Target {
        name: "throughput over iceoryx2".into(),
        goal: "≥ 100 000 events/s with zero loss".into(),
        measured: format!("{best:.0} events/s (busy-poll)"),
        met: best >= 100_000.0,
        note: sched("two spinning threads need both cores and are"),
    });
    if let Some(l) = &s.load {
        t.push(Target {
            name: "load at 100× the instrument rate".into(),
            goal: format!("{:.0} events/s offered for ≥ 60 s: zero loss or every loss counted under a reason; RSS bounded", l.asked_hz),
            measured: format!("{} sent ({:.0}/s offered), {} decisions, {} drops, {} unaccounted; peak RSS {:.1} MiB", l.sent, l.offered_hz, l.decisions, l.drops, l.unaccounted, l.vm_hwm_kib as f64 / 1024.0),
            met: l.unaccounted == 0 && l.events_in == l.decisions + l.drops && l.duration_s >= 60.0,
            note: if l.duration_s < 60.0 { format!("quick run: {:.0} s only", l.duration_s) } else { sched("the generator and the sorter spin and are") },
        });
    }
    let default_model = MixtureKind::default().name();
    for scene in ["dopc", "mixed", "drift"] {
        if let Some(c) = s
            .error
            .iter()
            .find(|c| c.scene == scene && c.default && c.model == default_model)
        {
            let e = err_at(c, 2000);
            let best = s
                .error
                .iter()
                .filter(|c| c.scene == scene && c.online)
                .filter_map(|c| err_at(c, 2000).map(|e| (e, format!("{} {}", c.model, c.setting))))
                .min_by(|a, b| a.0.total_cmp(&b.0));
            let at = c.points.iter().find(|p| p.events == 2000);
            t.push(Target {
                name: format!("running K after 2000 events, {scene}"),
                goal: format!("each vesicle class within 5 % of the batch K (default settings: {}, {} mixture; seed 11)", c.setting, c.model),
                measured: e.map_or("not available (fewer than 2000 events or no running K)".into(), |e| {
                    let mut m = format!("{:.1} %", 100.0 * e);
                    if let Some(z) = at.and_then(|p| p.floor_units) {
                        let _ = write!(m, " ({z:.1} bootstrap SE of the batch K)");
                    }
                    m
                }),
                met: e.is_some_and(|e| e <= 0.05),
                note: {
                    let mut note = best.map_or(String::new(), |(e, n)| format!("best setting: {n}, {:.1} %", 100.0 * e));
                    if let (Some(e), Some(a)) = (e, at.and_then(|p| p.agreement)) {
                        if e > 0.05 && a < 0.9 {
                            let _ = write!(note, "; why: only {:.1} % of the events are in the batch's class, so the online classes are another decomposition of the mixture than the batch fit of 2000 events ({} model changes adopted by then)", 100.0 * a, at.map_or(0, |p| p.model_changes));
                        }
                    }
                    note
                },
            });
        }
    }
    if let Some(sec) = &s.seeds {
        for x in sec.summaries.iter().filter(|x| x.model == default_model) {
            let worst = match (x.worst_seed, x.worst_err) {
                (Some(w), Some(e)) => format!("worst seed {w}: {:.2} %", 100.0 * e),
                (Some(w), None) => {
                    format!("worst seed {w}: a class without K or other classes than the batch")
                }
                _ => "no seed".into(),
            };
            t.push(Target {
                name: format!("running K over {} seeds, {}", x.seeds, x.scene),
                goal: format!("every seed ({} events, default settings, {} mixture): each vesicle class within 2 % of the batch K; ≥ 99 % of the events decided after the last model change in the batch's class", x.events, x.model),
                measured: format!(
                    "{}/{} within 2 % ({worst}); agreement after the last change ≥ {} % (all post-warm-up events ≥ {} %)",
                    x.within_2pct,
                    x.seeds,
                    opt_pct2(x.min_agreement_after_change),
                    opt_pct2(x.min_agreement)
                ),
                met: x.within_2pct == x.seeds
                    && x.min_agreement_after_change.is_some_and(|a| a >= 0.99),
                note: if s.quick {
                    format!("quick run: {} seeds of {} events only", x.seeds, x.events)
                } else {
                    String::new()
                },
            });
        }
    }
    t
}

fn write_plots(s: &BenchSummary, out: &Path) -> Result<Vec<String>> {
    let mut files = Vec::new();
    let mut save = |name: &str, svg: String| -> Result<()> {
        std::fs::write(out.join(name), svg)?;
        files.push(name.to_string());
        Ok(())
    };
    if let Some(g) = &s.gate {
        save("gate_quality.svg", crate::gate::gate_plot(g))?;
    }
    // Latency percentiles, service vs bare, per transport and rate.
    let qs = [("p50", 0.5), ("p90", 0.9), ("p99", 0.99), ("p99.9", 0.999)];
    let rates: Vec<String> = s
        .e2e
        .iter()
        .map(|r| r.rate.clone())
        .fold(Vec::new(), |mut v, r| {
            if !v.contains(&r) {
                v.push(r);
            }
            v
        });
    for rate in &rates {
        let mut series = Vec::new();
        for tp in Tp::ALL {
            for side in [Side::Service, Side::Bare] {
                if let Some(r) = find_e2e(s, tp, side, rate) {
                    let p = r.latency_us;
                    let ys = [p.p50, p.p90, p.p99, p.p999];
                    series.push(Series {
                        name: format!(
                            "{} {}",
                            tp.name(),
                            if side == Side::Bare {
                                "bare"
                            } else {
                                "service"
                            }
                        ),
                        pts: qs
                            .iter()
                            .zip(ys)
                            .map(|((_, q), y)| (1.0 / (1.0 - q), y as f64))
                            .collect(),
                        dashed: side == Side::Bare,
                        markers: false,
                    });
                }
            }
        }
        let slug = rate
            .replace("/s", "hz")
            .replace(|c: char| !c.is_ascii_alphanumeric(), "");
        save(
            &format!("latency_{slug}.svg"),
            line_plot(
                &format!("send → decision latency at {rate}"),
                "1 / (1 − quantile): 2 = p50, 10 = p90, 100 = p99, 1000 = p99.9",
                "latency (µs)",
                &series,
                true,
                true,
                None,
            ),
        )?;
    }
    // Latency vs achieved rate (sweep).
    let mut series = Vec::new();
    for tp in Tp::ALL {
        let pts: Vec<&SweepPoint> = s.sweep.iter().filter(|p| p.transport == tp).collect();
        if pts.is_empty() {
            continue;
        }
        series.push(Series {
            name: format!("{} p50", tp.name()),
            pts: pts
                .iter()
                .map(|p| (p.run.achieved_hz, p.run.latency_us.p50 as f64))
                .collect(),
            dashed: false,
            markers: false,
        });
        series.push(Series {
            name: format!("{} p99.9", tp.name()),
            pts: pts
                .iter()
                .map(|p| (p.run.achieved_hz, p.run.latency_us.p999 as f64))
                .collect(),
            dashed: true,
            markers: false,
        });
    }
    save(
        "latency_vs_rate.svg",
        line_plot(
            "latency vs achieved rate (paced sweep, service)",
            "achieved events/s",
            "latency (µs)",
            &series,
            true,
            true,
            None,
        ),
    )?;
    // Error vs events / time, per scene and model, with the bootstrap floor.
    let d = Setting::default_for(MixtureKind::default());
    let plotted = |c: &ErrorCurve| {
        !c.online
            || c.default
            || s.quick
            || (c.warmup == d.warmup && c.alpha == d.alpha)
            || (c.alpha == d.alpha && c.lambda == d.lambda)
            || (c.warmup == d.warmup && c.alpha == 1.0 && c.lambda == 0.0)
    };
    for scene in ["dopc", "mixed", "drift"] {
        for model in [MixtureKind::Deconvolved, MixtureKind::Plain].map(MixtureKind::name) {
            let cs: Vec<&ErrorCurve> = s
                .error
                .iter()
                .filter(|c| c.scene == scene && c.model == model && plotted(c))
                .collect();
            if cs.is_empty() {
                continue;
            }
            let ser = |x: &dyn Fn(&ErrPoint) -> f64| {
                cs.iter()
                    .map(|c| Series {
                        name: c.setting.clone(),
                        pts: c
                            .points
                            .iter()
                            .filter_map(|p| p.err_batch.map(|e| (x(p), 100.0 * e)))
                            .collect(),
                        dashed: !c.online,
                        markers: false,
                    })
                    .collect::<Vec<_>>()
            };
            let mut by_events = ser(&|p| p.events as f64);
            if let Some(f) = s
                .error_floor
                .iter()
                .find(|f| f.scene == scene && f.model == model)
            {
                by_events.push(Series {
                    name: "floor: bootstrap SE of the batch K".into(),
                    pts: f
                        .points
                        .iter()
                        .filter_map(|p| p.floor.map(|e| (p.events as f64, 100.0 * e)))
                        .collect(),
                    dashed: true,
                    markers: false,
                });
            }
            save(
                &format!("error_vs_events_{scene}_{model}.svg"),
                line_plot(
                    &format!("{scene}, {model} mixture: running K vs batch K on the same events"),
                    "events processed",
                    "max |K_run / K_batch − 1| over vesicle classes (%)",
                    &by_events,
                    false,
                    true,
                    Some((5.0, "5 % target")),
                ),
            )?;
            save(
                &format!("error_vs_time_{scene}_{model}.svg"),
                line_plot(
                    &format!("{scene}, {model} mixture: error vs compute time"),
                    "cumulative compute (ms)",
                    "max |K_run / K_batch − 1| (%)",
                    &ser(&|p| p.compute_ms),
                    true,
                    true,
                    Some((5.0, "5 % target")),
                ),
            )?;
        }
    }
    // Compute per event vs error reached at 2000 events.
    let mut series = Vec::new();
    for scene in ["dopc", "mixed", "drift"] {
        for model in [MixtureKind::Deconvolved, MixtureKind::Plain].map(MixtureKind::name) {
            for online in [true, false] {
                let pts: Vec<(f64, f64)> = s
                    .error
                    .iter()
                    .filter(|c| c.scene == scene && c.model == model && c.online == online)
                    .filter_map(|c| {
                        err_at(c, 2000)
                            .or_else(|| c.points.last().and_then(|p| p.err_batch))
                            .map(|e| (c.ns_per_event, 100.0 * e))
                    })
                    .collect();
                if pts.is_empty() {
                    continue;
                }
                series.push(Series {
                    name: format!(
                        "{scene} {model} {}",
                        if online { "online" } else { "batch refit" }
                    ),
                    pts,
                    dashed: false,
                    markers: true,
                });
            }
        }
    }
    save(
        "compute_vs_error.svg",
        line_plot(
            "compute per event vs error after 2000 events",
            "compute per event (ns)",
            "max |K_run / K_batch − 1| (%)",
            &series,
            true,
            true,
            Some((5.0, "5 % target")),
        ),
    )?;
    Ok(files)
}

fn pct_row(p: &Pcts, unit_div: f64) -> String {
    let f = |v: u64| fmt_tick(v as f64 / unit_div);
    format!(
        "{} | {} | {} | {} | {} | {}",
        f(p.p50),
        f(p.p90),
        f(p.p99),
        f(p.p999),
        f(p.max),
        p.n
    )
}

fn opt_pct(v: Option<f64>) -> String {
    v.map_or("–".into(), |e| format!("{:.1}", 100.0 * e))
}

fn opt_pct2(v: Option<f64>) -> String {
    v.map_or("–".into(), |e| format!("{:.2}", 100.0 * e))
}

fn report_md(s: &BenchSummary) -> String {
    let m = &s.machine;
    let mut r = String::new();
    let _ = writeln!(
        r,
        "# guvsort bench{}\n",
        if s.quick { " (quick smoke run)" } else { "" }
    );
    let _ = writeln!(r, "Absolute numbers are those of the machine below — a **2-core VM shared with other engineers' builds and benchmarks** when run for the repository; compare the ratios measured in the same run (service vs bare transport), not absolute values across runs. Every number here was measured by the run that wrote this file (`bench/src/bench.rs`).\n");
    let _ = writeln!(r, "## Machine and run\n\n| | |\n|---|---|");
    let _ = writeln!(r, "| date | {} |\n| git rev | {} |\n| command | `{}` |\n| build | {} |\n| nproc | {} |\n| CPU | {} |\n| load (1, 5, 15 min) at start | {} |\n| load at end | {} |\n", m.date_utc, m.git_rev, m.command, m.build, m.nproc, m.cpu_model, m.load_start, m.load_end);

    let _ = writeln!(
        r,
        "## Targets\n\n| target | goal | measured | met | note |\n|---|---|---|---|---|"
    );
    for t in &s.targets {
        let _ = writeln!(
            r,
            "| {} | {} | {} | {} | {} |",
            t.name,
            t.goal,
            t.measured,
            if t.met { "**yes**" } else { "**no**" },
            t.note
        );
    }

    let c = &s.compute;
    let _ = writeln!(r, "\n## Per-event compute (no transport)\n\n`Sorter::decide` and `Sorter::learn` on the `{}` scene's contours (≤ 1024 points; mean {:.0}, max {}), after warm-up (prior from a batch fit), {} calls, each timed with `Instant` (timer overhead ≈ {} ns, included).\n", c.scene, c.mean_points, c.max_points, c.events, c.timer_overhead_ns);
    let _ = writeln!(r, "| stage | p50 µs | p90 µs | p99 µs | p99.9 µs | max µs | n |\n|---|---|---|---|---|---|---|");
    let _ = writeln!(
        r,
        "| decide | {} |\n| learn | {} |\n| decide + learn | {} |",
        pct_row(&c.decide_ns, 1e3),
        pct_row(&c.learn_ns, 1e3),
        pct_row(&c.decide_learn_ns, 1e3)
    );
    for (len, p) in &c.by_length {
        let _ = writeln!(
            r,
            "| decide, ellipse of {len} points | {} |",
            pct_row(p, 1e3)
        );
    }
    let _ = writeln!(r, "\nThe ellipse rows are rejected by the area gate after features and direct law (they are far larger than a vesicle), so they show the contour-length cost; the max column is a single worst call and on a shared VM usually a preemption.\n");

    let _ = writeln!(r, "## End-to-end latency: replay → serve → decision back\n\nThree threads in this process (replay, serve or bare echo; the client polls for decisions between sends), the `mixed` scene's contours (`ContourEvent` payload), a sorter started from a prior model (no warm-up in the measurement), its background refit thread at `refit.nice = {BENCH_REFIT_NICE}` (the default is 0; at 0 the refit takes a core from the sorter on 2 cores, `service::refit::set_nice`). **bare** = the same transport ports and wait mode answering each event with a `SortDecision` without computing. Latency is send → decision receipt at the replayer, µs, HDR histogram with 1 µs resolution.\n");
    let _ = writeln!(r, "| transport | side | rate | sent | decisions | missing | achieved/s | p50 | p90 | p99 | p99.9 | max | service/bare p50 | service/bare p99.9 |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    for e in &s.e2e {
        let bare = find_e2e(s, e.transport, Side::Bare, &e.rate);
        let ratio = |f: fn(&Pcts) -> u64| match (e.side, &bare) {
            (Side::Service, Some(b)) => format!(
                "{:.2}",
                f(&e.latency_us) as f64 / f(&b.latency_us).max(1) as f64
            ),
            _ => String::new(),
        };
        let p = &e.latency_us;
        let _ = writeln!(
            r,
            "| {} | {:?} | {} | {} | {} | {} | {:.0} | {} | {} | {} | {} | {} | {} | {} |",
            e.transport.name(),
            e.side,
            e.rate,
            e.sent,
            e.decisions,
            e.missing,
            e.achieved_hz,
            p.p50,
            p.p90,
            p.p99,
            p.p999,
            p.max,
            ratio(|p| p.p50),
            ratio(|p| p.p999)
        );
    }
    let _ = writeln!(r, "\nEach transport and rate row above is {PAIRS} alternating blocks, bare then service, merged per side; the ratios in the table are of the merged rows. Per pair (one bare block and the service block right after it), the service/bare ratio at each percentile; median over the pairs, with min–max:\n");
    let _ = writeln!(r, "| transport | rate | pairs × events | p50 | p90 | p99 | p99.9 |\n|---|---|---|---|---|---|---|");
    for x in &s.latency_pairs {
        let f = |(m, lo, hi): (f64, f64, f64)| format!("{m:.2} ({lo:.2}–{hi:.2})");
        let _ = writeln!(
            r,
            "| {} | {} | {} × {} | {} | {} | {} | {} |",
            x.transport.name(),
            x.rate,
            x.pairs,
            x.block_events,
            f(x.p50),
            f(x.p90),
            f(x.p99),
            f(x.p999)
        );
    }
    for f in s
        .files
        .iter()
        .filter(|f| f.starts_with("latency_") && *f != "latency_vs_rate.svg")
    {
        let _ = writeln!(r, "\n![{f}]({f})");
    }

    let _ = writeln!(r, "\n## Throughput\n\n`Rate::Max`: as fast as the sorter answers with at most *window* events in flight (flow control; zero loss unless a queue overflows). Paced sweep: events sent at a fixed rate for about a second; a rate is **sustained** when every event got its decision and the achieved rate is within 3 % of it (the sweep stops after two failures).\n");
    let _ = writeln!(r, "| transport | window | events | missing | events/s | p50 µs | p99.9 µs |\n|---|---|---|---|---|---|---|");
    for e in &s.throughput {
        let _ = writeln!(
            r,
            "| {} | {} | {} | {} | {:.0} | {} | {} |",
            e.transport.name(),
            e.rate,
            e.sent,
            e.missing,
            e.achieved_hz,
            e.latency_us.p50,
            e.latency_us.p999
        );
    }
    if !s.sweep.is_empty() {
        let _ = writeln!(r, "\n| transport | asked/s | achieved/s | missing | sustained | p50 µs | p99 µs | p99.9 µs | max µs |\n|---|---|---|---|---|---|---|---|---|");
        for p in &s.sweep {
            let l = &p.run.latency_us;
            let _ = writeln!(
                r,
                "| {} | {:.0} | {:.0} | {} | {} | {} | {} | {} | {} |",
                p.transport.name(),
                p.asked_hz,
                p.run.achieved_hz,
                p.run.missing,
                if p.sustained { "yes" } else { "no" },
                l.p50,
                l.p99,
                l.p999,
                l.max
            );
        }
        let _ = writeln!(r, "\n![latency vs rate](latency_vs_rate.svg)");
    }
    let _ = writeln!(
        r,
        "\n**Highest zero-loss rate** (best of the `max` runs and sustained sweep points):\n"
    );
    for tp in Tp::ALL {
        let _ = writeln!(
            r,
            "- {}: {}",
            tp.name(),
            max_zero_loss(s, tp).map_or("none".into(), |v| format!("{v:.0} events/s"))
        );
    }

    let _ = writeln!(r, "\n## Error against run time\n\nThe `Sorter` driven directly (`study::drive`: no transport; warm-up fit and refits in line, so runs are deterministic) on `dopc`, `mixed` and `drift` scenes (seed 11), with each mixture model (`deconvolved`, the default, and `plain`) for the sorter and for the batch it is judged against. At each checkpoint the running K per class (`Sorter::report()`, collective law on the running per-class line fit) is compared with the batch `analyze` of the **same events so far** (error = max over vesicle classes of |K_run/K_batch − 1|) and with the scene's ground truth (for `drift` the K in force at that event: it steps from the soft K to a stiffer one at half the events). Agreement = share of events classified online after warm-up that the batch puts in the same class. Settings `online wW αA λL` are warm-up size, step-size exponent and forgetting with the sorter's background refit **off**; `+ refit` has it on (in line), and `(default)` marks the sorter's defaults. The alternative \"batch refit every N\" runs the full batch method every N events (features included) and keeps its numbers until the next refit; its compute per event is the online decide + learn plus the refits' time spread over all events. Compute per event of the online settings is decide + learn including the in-line warm-up fit and refits.\n");
    let _ = writeln!(r, "**Statistical floor.** At a few checkpoints the first n events are resampled with replacement and the whole batch method (same model) is rerun on each resample; the spread of each class's batch K over the resamples is the bootstrap standard error (SE) of the batch K at n events — half the central 68.3 % range of the resampled K, which is the standard deviation for a normal spread but is not inflated by the few resamples whose fit lands in another decomposition (the plain sd is in `report.json`, `error_floor`). It is drawn on the error-vs-events plots (max over vesicle classes of SE/K), and \"in SE\" below is the online–batch distance in units of it (max over vesicle classes of |K_run − K_batch| / SE): below about 1 the running K is as close to the batch K as the batch K itself is to a rerun of the measurement.\n");
    let _ = writeln!(r, "| scene | model | setting | compute ns/event | err vs batch @500 % | @1000 | @2000 | @end | in SE @2000 | in SE @end | err vs truth @2000 % | @end | agreement @2000 % | @end | model changes |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    let units = |v: Option<f64>| v.map_or("–".into(), |z| format!("{z:.2}"));
    for c in &s.error {
        let at = |n: usize| c.points.iter().find(|p| p.events == n);
        let end = c.points.last();
        let _ = writeln!(
            r,
            "| {} | {} | {} | {:.0} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            c.scene,
            c.model,
            c.setting,
            c.ns_per_event,
            opt_pct(at(500).and_then(|p| p.err_batch)),
            opt_pct(at(1000).and_then(|p| p.err_batch)),
            opt_pct(at(2000).and_then(|p| p.err_batch)),
            opt_pct(end.and_then(|p| p.err_batch)),
            units(at(2000).and_then(|p| p.floor_units)),
            units(end.and_then(|p| p.floor_units)),
            opt_pct(at(2000).and_then(|p| p.err_truth)),
            opt_pct(end.and_then(|p| p.err_truth)),
            opt_pct(at(2000).and_then(|p| p.agreement)),
            opt_pct(end.and_then(|p| p.agreement)),
            end.map_or(0, |p| p.model_changes),
        );
    }
    let _ = writeln!(r, "\nThe floor per checkpoint (relative SE of each class's batch K; class 0 is the outlier class, not part of the floor; resamples used = those whose batch gave the same classes, each with a K) and the default online setting's distance in units of it:\n\n| scene | model | events | resamples used | SE / K per class % | floor % | default online err % | in SE |\n|---|---|---|---|---|---|---|---|");
    for f in &s.error_floor {
        let dc = s
            .error
            .iter()
            .find(|c| c.scene == f.scene && c.model == f.model && c.default);
        for p in &f.points {
            let cp = dc.and_then(|c| c.points.iter().find(|q| q.events == p.events));
            let rel: Vec<String> = p
                .rel_se
                .iter()
                .map(|v| v.map_or("–".into(), |v| format!("{:.2}", 100.0 * v)))
                .collect();
            let _ = writeln!(
                r,
                "| {} | {} | {} | {}/{} | {} | {} | {} | {} |",
                f.scene,
                f.model,
                p.events,
                p.used,
                p.resamples,
                rel.join(", "),
                opt_pct(p.floor),
                opt_pct(cp.and_then(|q| q.err_batch)),
                units(cp.and_then(|q| q.floor_units))
            );
        }
    }
    let _ = writeln!(r, "\nK per class at the last checkpoint (default online setting; N/m; class 0 is the outlier class):\n\n| scene | model | events | class | running | batch | truth |\n|---|---|---|---|---|---|---|");
    for c in s.error.iter().filter(|c| c.online && c.default) {
        if let Some(p) = c.points.last() {
            for i in 0..p.k_running.len().max(p.k_batch.len()) {
                let f = |v: Option<&Option<f64>>| {
                    v.copied()
                        .flatten()
                        .map_or("–".into(), |k| format!("{k:.3}"))
                };
                let _ = writeln!(
                    r,
                    "| {} | {} | {} | {i} | {} | {} | {} |",
                    c.scene,
                    c.model,
                    p.events,
                    f(p.k_running.get(i)),
                    f(p.k_batch.get(i)),
                    f(p.k_truth.get(i))
                );
            }
        }
    }
    for f in s
        .files
        .iter()
        .filter(|f| f.starts_with("error_vs_") || *f == "compute_vs_error.svg")
    {
        let _ = writeln!(r, "\n![{f}]({f})");
    }
    if let Some(sec) = &s.seeds {
        let _ = writeln!(r, "\n## Running K over seeds\n\nThe live mixture over {} seeds per scene (seeds 0–{}), {} events each (`study::run_seed`: the sorter at its defaults — in-line warm-up of {} events, refit on — driven directly, no transport), with each mixture model, against the batch `analyze` of the same events with the same model. **within 2 %**: seeds whose running K of every vesicle class ends within 2 % of the batch K. **worst**: the seed with the largest such error (\"no K\": a class without a running K, or other classes than the batch). **agreement**: share of the events decided after warm-up that the batch puts in the same class, over all of them and over those decided after the seed's last model change; the lowest over the seeds, with its seed. **changes**: seeds that adopted a model change (a refit), and over those the events_in at the first and at the last change (median / largest). `mixed-outliers10` is `mixed` with 10 % convex outliers. The section took {:.0} s (seeds on {} threads).\n", sec.seeds, sec.seeds.saturating_sub(1), sec.events, Setting::default_for(MixtureKind::default()).warmup, sec.wall_s, std::thread::available_parallelism().map_or(1, |n| n.get()));
        let _ = writeln!(r, "| scene | model | within 2 % | worst seed: err % | lowest agreement, all post-warm-up % (seed) | lowest agreement after the last change % (seed) | seeds with a change | first change at events (median / max) | last change at (median / max) | most changes in a seed | NaN / unaccounted seeds |\n|---|---|---|---|---|---|---|---|---|---|---|");
        let u = |v: Option<u64>| v.map_or("–".into(), |v| v.to_string());
        for x in &sec.summaries {
            let _ = writeln!(
                r,
                "| {} | {} | {}/{} | {}: {} | {} ({}) | {} ({}) | {} | {} / {} | {} / {} | {} | {} / {} |",
                x.scene,
                x.model,
                x.within_2pct,
                x.seeds,
                u(x.worst_seed),
                x.worst_err.map_or("no K".into(), |e| format!("{:.2}", 100.0 * e)),
                opt_pct2(x.min_agreement),
                u(x.min_agreement_seed),
                opt_pct2(x.min_agreement_after_change),
                u(x.min_agreement_after_change_seed),
                x.seeds_with_change,
                u(x.median_first_change_at),
                u(x.max_first_change_at),
                u(x.median_last_change_at),
                u(x.max_last_change_at),
                x.max_changes,
                x.seeds_with_nan,
                x.seeds_unaccounted
            );
        }
        let _ = writeln!(r, "\nEvery seed's numbers (running and batch K per class, changes, agreement) are in `report.json` under `seeds.runs`.");
    }
    if !s.zenoh_payload.is_empty() {
        let _ = writeln!(r, "\n## zenoh: trimmed vs full event payload\n\nThe service over zenoh TCP loopback, events sent as their header and used points (40 + 4·n bytes, what `replay --to zenoh` and the Python client send) or as the whole 16 424-byte struct; two runs of each, alternating. Latency: send → decision at the replayer, µs.\n\n| payload | rate asked | sent | decisions | missing | achieved /s | p50 | p90 | p99 | p99.9 | max | n |\n|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
        for x in &s.zenoh_payload {
            let kind = if x.transport == Tp::ZenohFull {
                "full 16 424 B"
            } else {
                "trimmed"
            };
            let _ = writeln!(
                r,
                "| {kind} | {} | {} | {} | {} | {:.0} | {} |",
                x.rate,
                x.sent,
                x.decisions,
                x.missing,
                x.achieved_hz,
                pct_row(&x.latency_us, 1.0)
            );
        }
    }
    if let Some(x) = &s.zenoh_router {
        let _ = writeln!(r, "\n{}", router_md(x));
    }
    if let Some(l) = &s.load {
        let _ = writeln!(r, "\n{}", load_md(l));
    }
    if let Some(g) = &s.gate {
        let _ = writeln!(r, "\n{}", crate::gate::gate_md(g));
    }
    let _ = writeln!(r, "\n## Profile\n");
    match &s.profile {
        Some(p) => {
            let _ = writeln!(r, "`valgrind --tool=callgrind --collect-atstart=no --toggle-collect=*compute_loop*` on the compute loop alone: 30 000 decide + learn calls on the `mixed` scene (the simulation and prior fit that set it up are not collected), `callgrind_annotate --inclusive=no`: instructions per function, top 20.\n\n```\n{p}\n```");
        }
        None => {
            let _ = writeln!(
                r,
                "Not run ({}).",
                if s.quick {
                    "quick run"
                } else {
                    "valgrind not found or failed"
                }
            );
        }
    }
    if let Some(p) = &s.peers {
        let _ = writeln!(r, "\n{p}");
    }
    r
}
