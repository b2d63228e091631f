//! Only the right peers (issue 16): the lab router of `deploy/zenoh/router-lab.json5`
//! (mutual TLS over QUIC, user/password, access control with default deny), opened in this
//! process on a free loopback port with certificates made by
//! `deploy/zenoh/make-lab-certs.sh` in a temporary directory.
//!
//! Each lab identity connects; a client without a certificate, with a certificate of
//! another CA, with a wrong password or over plain TCP is refused; the monitor's
//! identity cannot put events or decisions (its puts reach neither the sorter nor the
//! gate: counted); and the whole live path — replay → serve → gate — works through the
//! router with one decision per event (and through a plain-TCP router, for comparison).
#![cfg(feature = "zenoh-tls")]

use crate::common::live;
use guvsort::client::{self, Client, ClientTransport, Rate, ReplayOptions};
use guvsort::service::config::{SorterConfig, TransportKind, WaitMode};
use guvsort::service::serve::{self, ServeOptions};
use guvsort::transport::zenoh::{
    DecisionSubscriber, EventPublisher, ReportSubscriber, Router, Session, SessionConfig, Sink,
    SinkOptions,
};
use guvsort::transport::{DecisionSink, ServiceNames, ZenohMode, ZenohSecurity};
use guvsort_proto::{ContourEvent, MeasurementInfo, ReasonCode, SortDecision, Verdict};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The names the lab router's rules are written for.
const PREFIX: &str = "guvsort";
const INSTRUMENT: &str = "rtdc1";
const TIMEOUT: Duration = Duration::from_secs(30);
/// Bound on a whole live-path run (a hang guard: 2000 events take seconds).
const LIVE_BOUND: Duration = Duration::from_secs(180);

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The lab CA and every identity's certificate, key and password, by the script.
fn make_certs(dir: &Path) {
    let o = std::process::Command::new("bash")
        .arg(repo().join("deploy/zenoh/make-lab-certs.sh"))
        .args([
            "-o",
            dir.to_str().unwrap(),
            "-i",
            INSTRUMENT,
            "-r",
            "127.0.0.1",
        ])
        .output()
        .expect("run make-lab-certs.sh");
    assert!(
        o.status.success(),
        "make-lab-certs.sh: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

struct Lab {
    _dir: tempfile::TempDir,
    certs: PathBuf,
    endpoint: String,
    _router: Router,
    /// No certificates or passwords: the identities are all empty.
    plain: bool,
}

/// The deploy config's router, its files and address replaced by the test's.
fn lab() -> Lab {
    lab_with(&[])
}

fn lab_with(extra: &[(&str, &str)]) -> Lab {
    let dir = tempfile::tempdir().unwrap();
    let certs = dir.path().join("tls");
    make_certs(&certs);
    let endpoint = format!("quic/127.0.0.1:{}", free_udp_port());
    let f = |name: &str| serde_json::to_string(certs.join(name).to_str().unwrap()).unwrap();
    let listen = serde_json::to_string(&[&endpoint]).unwrap();
    let (ca, cert, key, dict) = (
        f("ca.pem"),
        f("router.pem"),
        f("router.key"),
        f("passwords.txt"),
    );
    let router = Router::open(
        &repo().join("deploy/zenoh/router-lab.json5"),
        &[
            ("listen/endpoints", listen.as_str()),
            ("transport/link/tls/root_ca_certificate", &ca),
            ("transport/link/tls/listen_certificate", &cert),
            ("transport/link/tls/listen_private_key", &key),
            ("transport/auth/usrpwd/dictionary_file", &dict),
        ]
        .iter()
        .chain(extra)
        .copied()
        .collect::<Vec<_>>(),
    )
    .unwrap_or_else(|e| panic!("lab router: {e}"));
    Lab {
        _dir: dir,
        certs,
        endpoint,
        _router: router,
        plain: false,
    }
}

/// A free UDP port on loopback (QUIC is UDP).
fn free_udp_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A plain-TCP router (`deploy/zenoh/router-loopback.json5`: no TLS, no passwords, no
/// access control), for the same topology without the encryption.
fn lab_plain() -> Lab {
    let dir = tempfile::tempdir().unwrap();
    let endpoint = format!("tcp/127.0.0.1:{}", live::free_port());
    let listen = serde_json::to_string(&[&endpoint]).unwrap();
    let router = Router::open(
        &repo().join("deploy/zenoh/router-loopback.json5"),
        &[("listen/endpoints", listen.as_str())],
    )
    .unwrap_or_else(|e| panic!("router: {e}"));
    Lab {
        certs: dir.path().join("no-certificates"),
        _dir: dir,
        endpoint,
        _router: router,
        plain: true,
    }
}

impl Lab {
    /// An identity made by the script: certificate, key, user and password file.
    fn identity(&self, name: &str) -> ZenohSecurity {
        if self.plain {
            return ZenohSecurity::default();
        }
        ZenohSecurity {
            root_ca: Some(self.certs.join("ca.pem")),
            certificate: Some(self.certs.join(format!("{name}.pem"))),
            private_key: Some(self.certs.join(format!("{name}.key"))),
            user: Some(name.into()),
            password_file: Some(self.certs.join(format!("{name}.password"))),
        }
    }

    fn session(&self, security: ZenohSecurity) -> Session {
        Session::open(
            &ServiceNames::new(PREFIX, INSTRUMENT).unwrap(),
            &SessionConfig {
                listen: vec![],
                connect: vec![self.endpoint.clone()],
                security,
                mode: ZenohMode::Client,
            },
        )
        .unwrap_or_else(|e| panic!("session: {e}"))
    }

    fn client(&self, name: &str) -> ClientTransport {
        ClientTransport::Zenoh {
            listen: vec![],
            connect: vec![self.endpoint.clone()],
            security: self.identity(name),
            mode: ZenohMode::Client,
        }
    }

    /// A sorter's scene config connecting to the router as `sorter-rtdc1`.
    fn sorter_config(&self) -> SorterConfig {
        let mut cfg = live::config("zenoh-tls", &live::Via::Zenoh(String::new()), 3);
        cfg.instrument = INSTRUMENT.into();
        cfg.transport.service_prefix = PREFIX.into();
        cfg.transport.input = TransportKind::Zenoh;
        cfg.transport.decisions = vec![TransportKind::Zenoh];
        cfg.transport.wait = WaitMode::Event;
        let id = self.identity("sorter-rtdc1");
        let z = &mut cfg.zenoh;
        z.mode = guvsort::service::config::ZenohMode::Client;
        z.listen = vec![];
        z.connect = vec![self.endpoint.clone()];
        z.tls_root_ca = id.root_ca;
        z.tls_certificate = id.certificate;
        z.tls_private_key = id.private_key;
        z.user = id.user;
        z.password_file = id.password_file;
        cfg
    }
}

fn wait_until(what: &str, mut ok: impl FnMut() -> bool) {
    let deadline = Instant::now() + TIMEOUT;
    while !ok() {
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Every lab identity reaches the router; a client without a certificate, with one of
/// another CA, with a wrong password, without a password, or over plain TCP, does not.
#[test]
fn lab_identities_connect_and_strangers_are_refused() {
    let lab = lab();
    let names = ["sorter-rtdc1", "acquisition-rtdc1", "gate-rtdc1", "monitor"];
    let good: Vec<Session> = names.iter().map(|n| lab.session(lab.identity(n))).collect();
    for (s, n) in good.iter().zip(names) {
        wait_until(&format!("{n} to reach the router"), || s.routers() == 1);
    }

    let wrong_password = lab.certs.join("wrong.password");
    std::fs::write(&wrong_password, "not-the-password\n").unwrap();
    let other_ca = tempfile::tempdir().unwrap();
    make_certs(other_ca.path());
    let other = |f: &str| Some(other_ca.path().join(f));
    let strangers: Vec<(&str, ZenohSecurity)> = vec![
        (
            "no certificate (the monitor's password)",
            ZenohSecurity {
                certificate: None,
                private_key: None,
                ..lab.identity("monitor")
            },
        ),
        (
            "a certificate of another CA",
            ZenohSecurity {
                root_ca: other("ca.pem"),
                certificate: other("monitor.pem"),
                private_key: other("monitor.key"),
                ..lab.identity("monitor")
            },
        ),
        (
            "a wrong password",
            ZenohSecurity {
                password_file: Some(wrong_password),
                ..lab.identity("monitor")
            },
        ),
        (
            "no user and password",
            ZenohSecurity {
                user: None,
                password_file: None,
                ..lab.identity("monitor")
            },
        ),
    ];
    // Plain TCP to the router's port, without any security (the router listens on
    // QUIC only).
    let plain = SessionConfig {
        listen: vec![],
        connect: vec![lab.endpoint.replace("quic/", "tcp/")],
        mode: ZenohMode::Client,
        ..Default::default()
    };
    let mut configs: Vec<(&str, SessionConfig)> = strangers
        .into_iter()
        .map(|(what, security)| {
            (
                what,
                SessionConfig {
                    listen: vec![],
                    connect: vec![lab.endpoint.clone()],
                    security,
                    mode: ZenohMode::Client,
                },
            )
        })
        .collect();
    configs.push(("plain TCP", plain));
    // Each retries for CLIENT_CONNECT_TIMEOUT (a good client got in well within it),
    // then its open fails: all at once.
    let names_ = ServiceNames::new(PREFIX, INSTRUMENT).unwrap();
    let results: Vec<(&str, Result<Session, String>)> = std::thread::scope(|s| {
        let handles: Vec<_> = configs
            .iter()
            .map(|(what, c)| {
                let n = &names_;
                (
                    *what,
                    s.spawn(move || Session::open(n, c).map_err(|e| e.to_string())),
                )
            })
            .collect();
        handles
            .into_iter()
            .map(|(what, h)| (what, h.join().unwrap()))
            .collect()
    });
    for (what, r) in results {
        match r {
            Ok(s) => panic!("a client with {what} was let in (routers: {})", s.routers()),
            Err(e) => assert!(e.contains("zenoh client session"), "{what}: {e}"),
        }
    }
    for (s, n) in good.iter().zip(names) {
        assert_eq!(s.routers(), 1, "{n} is still connected");
    }
}

fn event(i: u64) -> ContourEvent {
    let mut e = ContourEvent::new(1, i, 0, 0);
    let pts: Vec<(u16, u16)> = (0..40u16).map(|k| (100 + k, 100 + (k * 7) % 13)).collect();
    e.set_points(&pts).unwrap();
    e
}

/// The monitor's identity (valid certificate, right password) publishes events, a
/// measurement and decisions as hard as it can: none reaches the sorter (its counters
/// count only the acquisition's events afterwards) or the gate (only the sorter's
/// decisions of those events arrive), while the monitor itself still receives reports.
#[test]
fn a_monitor_identity_cannot_put_events_or_decisions() {
    let lab = lab();
    const M: u64 = 20;
    let mut cfg = lab.sorter_config();
    cfg.transport.reports = vec![TransportKind::Zenoh];
    cfg.population.report_interval_ms = 50;
    let serve_cfg = cfg.clone();
    let server = std::thread::spawn(move || {
        serve::serve(
            &serve_cfg,
            ServeOptions {
                max_events: Some(M),
                ..ServeOptions::default()
            },
        )
    });
    let gate = lab.session(lab.identity("gate-rtdc1"));
    let mut decisions = DecisionSubscriber::new(&gate, 4096).unwrap();
    let monitor = lab.session(lab.identity("monitor"));
    let mut reports = ReportSubscriber::new(&monitor, 64).unwrap();
    wait_until("the monitor to reach the router", || monitor.routers() == 1);

    // The monitor, trying to inject: a measurement, events, decisions.
    let mut fake_feed = EventPublisher::new(&monitor, true).unwrap();
    let mut fake_sink = Sink::new(&monitor, SinkOptions::default()).unwrap();
    // The sorter's and the gate's subscriptions are known to everyone (the router
    // tells of them); the puts themselves are what the router must refuse.
    fake_feed.wait_for_subscribers(TIMEOUT).unwrap();
    fake_sink.wait_for_decision_subscribers(TIMEOUT).unwrap();
    fake_feed
        .publish_measurement(&MeasurementInfo::new(1, 0.34, 0.04, 20.0))
        .unwrap();
    for i in 0..200u64 {
        fake_feed.publish_event(&event(1_000_000 + i)).unwrap();
        let mut d = SortDecision::new(&event(2_000_000 + i), Verdict::Sort, ReasonCode::SORT);
        d.event_index = 2_000_000 + i;
        fake_sink.send_decision(&d).unwrap();
    }
    let mut got: Vec<SortDecision> = Vec::new();
    let until = Instant::now() + Duration::from_secs(2);
    while Instant::now() < until {
        decisions
            .wait(Duration::from_millis(100), |d| got.push(*d))
            .unwrap();
    }
    assert!(
        got.is_empty(),
        "the gate received {} decisions put or caused by the monitor",
        got.len()
    );

    // The acquisition's events go through (the same path was open all along).
    let acq = lab.session(lab.identity("acquisition-rtdc1"));
    let mut feed = EventPublisher::new(&acq, true).unwrap();
    feed.wait_for_subscribers(TIMEOUT).unwrap();
    std::thread::sleep(Duration::from_millis(300));
    feed.publish_measurement(&MeasurementInfo::new(1, 0.34, 0.04, 20.0))
        .unwrap();
    for i in 0..M {
        feed.publish_event(&event(i)).unwrap();
    }
    let summary = server
        .join()
        .unwrap()
        .unwrap_or_else(|e| panic!("serve: {e}"));
    let deadline = Instant::now() + TIMEOUT;
    while (got.len() as u64) < M && Instant::now() < deadline {
        decisions
            .wait(Duration::from_millis(100), |d| got.push(*d))
            .unwrap();
    }
    // Stragglers of the monitor would show up here.
    decisions
        .wait(Duration::from_millis(500), |d| got.push(*d))
        .unwrap();
    let mut idx: Vec<u64> = got.iter().map(|d| d.event_index).collect();
    idx.sort_unstable();
    assert_eq!(
        idx,
        (0..M).collect::<Vec<_>>(),
        "the gate got the sorter's decisions of the acquisition's events, and nothing else"
    );
    assert_eq!(
        summary.counters.events_in, M,
        "serve counted only the acquisition's events"
    );
    assert_eq!(summary.counters.decided() + summary.counters.dropped(), M);
    let mut n_reports = 0;
    let deadline = Instant::now() + TIMEOUT;
    while n_reports == 0 && Instant::now() < deadline {
        n_reports += reports.wait(Duration::from_millis(100), |_| {}).unwrap();
    }
    assert!(
        n_reports > 0,
        "the monitor may subscribe: it receives reports"
    );
}

/// replay (as acquisition-rtdc1) → serve (sorter-rtdc1) → gate (gate-rtdc1), all
/// through the lab router (mutual TLS over QUIC, passwords, access control): one
/// decision per event at the replayer and at the gate, and serve accounts for every
/// event (`events_in = decisions + drops`, no drops).
///
/// Through a `tls/` (TLS over TCP) router the same run lost a whole flow-control window
/// of decisions in about half the runs of 1200 events and then waited for them: zenoh
/// 1.10 closes a TLS link when a write meets the reader mid-batch, and what was in
/// flight is lost (eclipse-zenoh/zenoh#2557; transport/src/zenoh.rs says more). The lab
/// router therefore listens on QUIC.
#[test]
fn the_live_path_through_the_lab_router_gives_one_decision_per_event() {
    live_path(&lab(), 2000);
}

/// The same path through a plain-TCP router (client mode, no TLS, no access control):
/// what the router and client mode do without the encryption.
#[test]
fn the_live_path_through_a_plain_router_gives_one_decision_per_event() {
    live_path(&lab_plain(), 2000);
}

fn live_path(lab: &Lab, n: usize) {
    let sim = guvsort::simulate::simulate(guvsort::simulate::Scene::Mixed, n, 5);
    let cfg = lab.sorter_config();
    let serve_cfg = cfg.clone();
    // A lost event must fail the test, not hang it: serve is stopped after the replay.
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let serve_stop = stop.clone();
    let server = std::thread::spawn(move || {
        serve::serve(
            &serve_cfg,
            ServeOptions {
                max_events: Some(n as u64),
                stop: Some(serve_stop),
                ..ServeOptions::default()
            },
        )
    });
    let names = ServiceNames::new(PREFIX, INSTRUMENT).unwrap();
    // The client ports stay on the thread that opens them (not Send).
    let (gate_client, gate_names) = (lab.client("gate-rtdc1"), names.clone());
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let (gate_tx, gate_rx) = std::sync::mpsc::channel();
    let gate_thread = std::thread::spawn(move || {
        let gate_client = Client::open(gate_client, gate_names).unwrap();
        let mut gate = gate_client.decisions().unwrap();
        ready_tx.send(()).unwrap();
        let mut seen = std::collections::HashMap::<u64, u32>::new();
        let deadline = Instant::now() + LIVE_BOUND;
        while (seen.len() as u64) < n as u64 && Instant::now() < deadline {
            gate.wait(Duration::from_millis(100), |d| {
                *seen.entry(d.event_index).or_default() += 1;
            })
            .unwrap();
        }
        // Duplicates would come here.
        gate.wait(Duration::from_millis(300), |d| {
            *seen.entry(d.event_index).or_default() += 1;
        })
        .unwrap();
        gate_tx.send(seen).unwrap();
        drop(gate_client);
    });

    ready_rx.recv_timeout(TIMEOUT).unwrap();
    // The replay in a thread of its own: `Rate::Max` sends on after 5 s without the
    // window's decisions, so a lost window would make it crawl, not fail.
    let acq = lab.client("acquisition-rtdc1");
    let (replay_tx, replay_rx) = std::sync::mpsc::channel();
    let contours: Vec<_> = sim.events.iter().map(|e| e.contour.clone()).collect();
    let info = client::measurement_info(1, &sim.meta, INSTRUMENT);
    std::thread::spawn(move || {
        let c = Client::open(acq, names).unwrap();
        let mut feeder = c.feeder(true).unwrap();
        let mut decisions = c.decisions().unwrap();
        feeder.wait_for_sorter(TIMEOUT).unwrap();
        // The sorter's decision publisher learns of both decision subscribers.
        std::thread::sleep(Duration::from_millis(500));
        let r = client::replay(
            &contours,
            &info,
            &mut feeder,
            &mut decisions,
            &ReplayOptions {
                rate: Rate::Max {
                    window: live::WINDOW,
                },
                loops: 1,
                measurement_id: 1,
                drain_timeout: Duration::from_secs(10),
            },
        );
        let _ = replay_tx.send(r.map_err(|e| e.to_string()));
    });
    let r = replay_rx
        .recv_timeout(LIVE_BOUND)
        .unwrap_or_else(|_| panic!("the replay of {n} events did not end within {LIVE_BOUND:?}"))
        .unwrap_or_else(|e| panic!("replay: {e}"));
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let summary = server
        .join()
        .unwrap()
        .unwrap_or_else(|e| panic!("serve: {e}"));
    let seen = gate_rx.recv_timeout(LIVE_BOUND).unwrap();
    gate_thread.join().unwrap();

    let n = n as u64;
    assert_eq!(
        (r.sent, r.decisions, r.missing, r.duplicates, r.unexpected),
        (n, n, 0, 0, 0),
        "replayer: one decision per event (first missing: {:?})",
        r.per_event.iter().position(Option::is_none)
    );
    let c = &summary.counters;
    assert_eq!(c.events_in, n, "serve took every event");
    assert_eq!(
        c.events_in,
        c.decided() + c.dropped(),
        "every event decided or counted as a drop"
    );
    assert_eq!(c.decided(), n, "serve decided every event");
    assert_eq!(
        seen.len() as u64,
        n,
        "the gate got a decision for every event"
    );
    assert!(seen.values().all(|&k| k == 1), "and exactly one each");
    assert!(
        r.by_reason[ReasonCode::WARMUP.code() as usize] < n,
        "past the warm-up, the mixture decided"
    );
}

/// A missing certificate stops serve before anything opens, naming the setting and
/// the path; so does a certificate without its key.
#[test]
fn serve_names_a_missing_certificate_file() {
    let lab_dir = tempfile::tempdir().unwrap();
    make_certs(lab_dir.path());
    let mut cfg = SorterConfig {
        instrument: INSTRUMENT.into(),
        ..SorterConfig::default()
    };
    cfg.transport.input = TransportKind::Zenoh;
    cfg.transport.decisions = vec![TransportKind::Zenoh];
    cfg.transport.reports = vec![];
    cfg.zenoh.connect = vec![format!("quic/127.0.0.1:{}", free_udp_port())];
    cfg.zenoh.tls_root_ca = Some(lab_dir.path().join("ca.pem"));
    let missing = lab_dir.path().join("no-such-sorter.pem");
    cfg.zenoh.tls_certificate = Some(missing.clone());
    cfg.zenoh.tls_private_key = Some(lab_dir.path().join("sorter-rtdc1.key"));
    let e = serve::serve(&cfg, ServeOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains(missing.to_str().unwrap()) && e.contains("TLS certificate"),
        "{e}"
    );
    cfg.zenoh.tls_certificate = Some(lab_dir.path().join("sorter-rtdc1.pem"));
    cfg.zenoh.tls_private_key = None;
    let e = serve::serve(&cfg, ServeOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("no private key"), "{e}");
}
