//! A Python client (`clients/python`, only PyPI `iceoryx2` / `eclipse-zenoh`) and the
//! Rust transport (`guvsort::transport`) understand each other — before `serve` exists.
//!
//! Why: labs write acquisition and gate code in Python. iceoryx2 matches payloads only by
//! type name, size and alignment, and zenoh carries raw bytes, so the only proof that the
//! two sides agree is a real round trip. Each test starts
//! `clients/python/tests/interop_peer.py` with the interpreter named by `GUVSORT_PYTHON`
//! and checks:
//!
//! * Python publishes a MeasurementInfo and N events; the Rust `Source` receives every
//!   one **byte-identical** to the same event built in Rust ([`expected_event`]).
//! * Rust publishes N varied `SortDecision`s; the Python subscriber prints each one's
//!   bytes (compared byte for byte) and its decoded fields (verdict and reason names,
//!   class, ln K, flags-dependent absent values).
//! * Rust publishes `PopulationReport`s; Python receives the same bytes and its decoded
//!   summary equals the Rust `PopulationSummary` of the same report.
//! * `python -m guvsort_client.replay` publishes a real `.rtdc` file (checked event by
//!   event against the file read with `guvsort::io`) and collects every decision of a
//!   sorter stand-in (`serve` does not exist yet); `python -m guvsort_client.gate`
//!   prints one trigger line per SORT decision; the README's ten-line example runs.
//! * Mismatched clients are refused, with their reason: a Python mirror with type name
//!   `guvsort.ContourEvent.v0` gets `IncompatibleTypes` from iceoryx2 (whichever side
//!   opens second); a message with version field 0 is refused by the version check on
//!   the receiving side (Python decisions; Rust events via `Wire::validate`).
//!
//! iceoryx2 services use a unique prefix per test (pid + test name); zenoh uses a free
//! loopback port. Every wait is bounded. Without `GUVSORT_PYTHON` each test prints
//! `SKIPPED: GUVSORT_PYTHON not set` and passes; CI always sets it.

use std::ffi::OsString;
use std::io::{BufRead, BufReader, Write};
use std::path::Path;
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::time::{Duration, Instant};

use guvsort::transport::{DecisionSink, EventSource, Incoming, ServiceNames};
use guvsort_proto::{
    class_flags, decision_flags, ContourEvent, DropReason, MeasurementInfo, MediumCode,
    PopulationReport, PopulationSummary, ReasonCode, SortDecision, Verdict, Wire, WireError,
};

const TIMEOUT: Duration = Duration::from_secs(30);

fn python() -> Option<OsString> {
    let p = std::env::var_os("GUVSORT_PYTHON");
    if p.is_none() {
        println!("SKIPPED: GUVSORT_PYTHON not set");
    }
    p
}

fn prefix(test: &str) -> String {
    format!("guvsort-test/{}-{}", std::process::id(), test)
}

/// The Python peer process with its stdout lines on a channel (for bounded reads).
struct Peer {
    child: Child,
    stdin: Option<ChildStdin>,
    lines: Receiver<String>,
    seen: Vec<String>,
}

impl Peer {
    /// `interop_peer.py` with `args`.
    fn start(python: &OsString, args: &[&str]) -> Peer {
        let client = Path::new(env!("CARGO_MANIFEST_DIR")).join("clients/python");
        let script = client.join("tests/interop_peer.py");
        let mut all = vec![script.to_str().unwrap()];
        all.extend_from_slice(args);
        Self::spawn(python, &all)
    }

    /// `python -m <module> args` (the client's command-line tools).
    fn module(python: &OsString, module: &str, args: &[&str]) -> Peer {
        let mut all = vec!["-m", module];
        all.extend_from_slice(args);
        Self::spawn(python, &all)
    }

    fn spawn(python: &OsString, args: &[&str]) -> Peer {
        let client = Path::new(env!("CARGO_MANIFEST_DIR")).join("clients/python");
        let mut child = Command::new(python)
            .args(args)
            .env("PYTHONPATH", &client)
            .env("PYTHONDONTWRITEBYTECODE", "1")
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {python:?}: {e}"));
        let stdout = child.stdout.take().unwrap();
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        let stdin = child.stdin.take();
        Peer {
            child,
            stdin,
            lines,
            seen: Vec::new(),
        }
    }

    /// The next line starting with `prefix` (other lines are kept in `seen`).
    fn expect(&mut self, prefix: &str) -> String {
        let deadline = Instant::now() + TIMEOUT;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(l) if l.starts_with(prefix) => return l,
                Ok(l) => self.seen.push(l),
                Err(RecvTimeoutError::Timeout) => panic!(
                    "no {prefix:?} line from Python within {TIMEOUT:?}; saw {:?}",
                    self.seen
                ),
                Err(RecvTimeoutError::Disconnected) => {
                    panic!(
                        "Python exited before printing {prefix:?} ({:?}); saw {:?}",
                        self.child.wait(),
                        self.seen
                    )
                }
            }
        }
    }

    /// Lines until one starts with `END` (inclusive).
    fn until_end(&mut self) -> Vec<String> {
        let mut out = Vec::new();
        loop {
            let l = self.expect("");
            let end = l.starts_with("END");
            out.push(l);
            if end {
                return out;
            }
        }
    }

    /// Lets the peer exit and returns its exit code (bounded wait, killed if stuck).
    fn finish(mut self) -> i32 {
        if let Some(mut s) = self.stdin.take() {
            let _ = writeln!(s, "DONE");
        }
        let deadline = Instant::now() + TIMEOUT;
        loop {
            if let Some(st) = self.child.try_wait().unwrap() {
                return st.code().unwrap_or(-1);
            }
            if Instant::now() >= deadline {
                let _ = self.child.kill();
                panic!("Python peer did not exit");
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        if matches!(self.child.try_wait(), Ok(None)) {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// The measurement `interop_peer.py::test_measurement` sends.
fn expected_measurement() -> MeasurementInfo {
    let mut m = MeasurementInfo::new(5, 0.34, 0.04, 20.0);
    m.temperature_c = 22.5;
    m.medium = MediumCode::CellCarrierB.code();
    m.roi_width = 250;
    m.roi_height = 80;
    m.set_instrument_id("inst").unwrap();
    m
}

/// Event `i` as `interop_peer.py::test_event` builds it.
fn expected_event(i: u64) -> ContourEvent {
    let mut e = ContourEvent::new(5, i, 1000 + i, 10 * i);
    let n = 20 + (i as usize * 37) % 500;
    let pts: Vec<(u16, u16)> = (0..n)
        .map(|k| {
            (
                (k as u16).wrapping_mul(3) ^ i as u16,
                (k as u16).wrapping_add(i as u16),
            )
        })
        .collect();
    e.set_points(&pts).unwrap();
    e
}

/// Receives until `n` events arrived (bounded).
fn collect(src: &mut dyn EventSource, n: usize) -> (Vec<MeasurementInfo>, Vec<ContourEvent>) {
    let (mut ms, mut es) = (Vec::new(), Vec::new());
    let deadline = Instant::now() + TIMEOUT;
    while es.len() < n {
        assert!(
            Instant::now() < deadline,
            "only {} of {n} events arrived from Python",
            es.len()
        );
        src.wait(Duration::from_millis(200), &mut |m| match m {
            Incoming::Measurement(m) => ms.push(m),
            Incoming::Event(e) => es.push(*e),
        })
        .unwrap();
    }
    (ms, es)
}

fn assert_events_identical(ms: &[MeasurementInfo], es: &[ContourEvent], n: u64) {
    assert_eq!(ms.len(), 1, "one MeasurementInfo");
    assert_eq!(
        ms[0].as_bytes(),
        expected_measurement().as_bytes(),
        "MeasurementInfo bytes"
    );
    assert_eq!(es.len() as u64, n);
    for (i, e) in es.iter().enumerate() {
        assert_eq!(
            e.as_bytes(),
            expected_event(i as u64).as_bytes(),
            "event {i} bytes"
        );
        e.validate().unwrap();
    }
}

/// N decisions that differ in every field a gate reads.
fn decisions(n: u64) -> Vec<SortDecision> {
    (0..n)
        .map(|i| {
            let (v, r) = match i % 3 {
                0 => (Verdict::Sort, ReasonCode::SORT),
                1 => (Verdict::NoSort, ReasonCode::LOW_CONFIDENCE),
                _ => (Verdict::Reject, ReasonCode::REJECT_POROSITY),
            };
            let mut d = SortDecision::new(&expected_event(i), v, r);
            if r != ReasonCode::REJECT_POROSITY {
                d.class = (i % 2) as i8;
                d.set_ln_k(Some(-3.0 + i as f64 / 8.0));
                d.posterior = 0.5 + i as f32 / 128.0;
                d.flags |= decision_flags::HAS_POSTERIOR;
            }
            d.recv_ns = 1_000_000 + i;
            d.send_ns = 1_000_500 + i;
            d
        })
        .collect()
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

/// Checks the Python peer's `DECISION` lines against what was sent.
fn assert_decisions_received(lines: &[String], sent: &[SortDecision]) {
    let got: Vec<&String> = lines
        .iter()
        .filter(|l| l.starts_with("DECISION "))
        .collect();
    assert_eq!(
        got.len(),
        sent.len(),
        "decisions received by Python: {lines:?}"
    );
    for (l, d) in got.iter().zip(sent) {
        let mut parts = l.splitn(3, ' ');
        parts.next();
        assert_eq!(
            parts.next().unwrap(),
            hex(d.as_bytes()),
            "decision {} bytes",
            d.event_index
        );
        let j: serde_json::Value = serde_json::from_str(parts.next().unwrap()).unwrap();
        assert_eq!(j["event_index"], d.event_index);
        assert_eq!(j["measurement_id"], d.measurement_id);
        assert_eq!(j["verdict"], d.verdict().unwrap().name());
        assert_eq!(j["reason"], d.reason().unwrap().name());
        assert_eq!(j["ln_k"].as_f64(), d.ln_k());
        assert_eq!(
            j["class"].as_i64(),
            (d.class >= 0).then_some(i64::from(d.class))
        );
        assert_eq!(
            j["posterior"].as_f64().map(|p| p as f32),
            (d.flags & decision_flags::HAS_POSTERIOR != 0).then_some(d.posterior)
        );
        assert_eq!(j["acq_timestamp_ns"], d.acq_timestamp_ns);
        assert_eq!(j["send_ns"], d.send_ns);
    }
    assert_eq!(lines.last().unwrap(), &format!("END {} 0", sent.len()));
}

/// Two population reports with classes, flags and counters filled in.
fn reports() -> Vec<PopulationReport> {
    (0..2u64)
        .map(|k| {
            let mut r = PopulationReport::new(5, k, 7_000 + k);
            r.events_in = 100 + k;
            r.decisions[ReasonCode::SORT.code() as usize] = 40 + k;
            r.decisions[ReasonCode::NOT_TARGET.code() as usize] = 60;
            r.drops[DropReason::SEQUENCE_GAP.code() as usize] = k;
            r.n_classes = 2;
            if k == 1 {
                // The second report announces an adopted model change (2 -> 3 classes):
                // Python lists only the valid entries, as Rust does.
                r.model_changes = 1;
                let ch = &mut r.last_change;
                ch.at_event = 90;
                ch.snapshot_events = 80;
                ch.old_n = 2;
                ch.new_n = 3;
                ch.ll_gain_nats = 12.5;
                ch.old_mean[..2].copy_from_slice(&[-3.0, -2.0]);
                ch.old_weight[..2].copy_from_slice(&[0.5, 0.5]);
                ch.new_mean[..3].copy_from_slice(&[-3.2, -2.6, -2.0]);
                ch.new_weight[..3].copy_from_slice(&[0.25, 0.25, 0.5]);
            }
            for (c, st) in r.classes.iter_mut().take(2).enumerate() {
                // Class 1 of the second report has no running K yet: Python must say
                // null, as Rust does, not 0.0 N/m.
                st.flags = class_flags::VALID
                    | if c == 1 {
                        class_flags::CI_HI_UNBOUNDED
                    } else {
                        0
                    }
                    | if c == 1 && k == 1 {
                        class_flags::NO_K_RUNNING
                    } else {
                        0
                    };
                st.n = 50 + c as u64;
                st.weight = 0.5;
                st.lnk_mean = -3.0 + c as f64;
                st.lnk_sd = 0.25;
                st.k_running = if c == 1 && k == 1 {
                    0.0
                } else {
                    0.05 * (c + 1) as f64
                };
                st.k_ci_lo = 0.04;
                st.k_ci_hi = if c == 1 { 0.0 } else { 0.06 };
                st.k_direct_median = 0.05;
            }
            r
        })
        .collect()
}

/// Checks the Python peer's `REPORT` lines: bytes, and the decoded summary equals the
/// Rust `PopulationSummary` of the same report (names, omitted zeros, absent = null).
fn assert_reports_received(lines: &[String], sent: &[PopulationReport]) {
    let got: Vec<&String> = lines.iter().filter(|l| l.starts_with("REPORT ")).collect();
    assert_eq!(
        got.len(),
        sent.len(),
        "reports received by Python: {lines:?}"
    );
    for (l, r) in got.iter().zip(sent) {
        let mut parts = l.splitn(3, ' ');
        parts.next();
        assert_eq!(
            parts.next().unwrap(),
            hex(r.as_bytes()),
            "report {} bytes",
            r.report_index
        );
        let py: serde_json::Value = serde_json::from_str(parts.next().unwrap()).unwrap();
        let rust = serde_json::to_value(PopulationSummary::from(r)).unwrap();
        assert_eq!(py, rust, "report {} decoded", r.report_index);
    }
    assert_eq!(lines.last().unwrap(), &format!("END {} 0", sent.len()));
}

// ---------------------------------------------------------------------------------------
// iceoryx2
// ---------------------------------------------------------------------------------------

mod iceoryx2 {
    use super::*;
    use guvsort::transport::iceoryx2::{Sink, Source, WaitMode};
    use guvsort::transport::TransportError;

    const N: u64 = 60; // below the events buffer (128): nothing may overflow

    #[test]
    fn python_events_reach_the_rust_source_byte_identical() {
        let Some(py) = python() else { return };
        let p = prefix("iox-events");
        let names = ServiceNames::new(&p, "inst").unwrap();
        // Event-driven: also shows that the Python publisher notifies.
        let mut src = Source::new(&names, WaitMode::EventDriven).unwrap();
        let mut peer = Peer::start(
            &py,
            &[
                "publish",
                "--transport",
                "iceoryx2",
                "--prefix",
                &p,
                "--n",
                &N.to_string(),
            ],
        );
        let (ms, es) = collect(&mut src, N as usize);
        assert_eq!(peer.expect("SENT"), format!("SENT {N}"));
        assert_events_identical(&ms, &es, N);
        assert_eq!(src.stats().sequence_gaps, 0);
        assert_eq!(peer.finish(), 0);
    }

    #[test]
    fn rust_decisions_reach_the_python_gate_decoded() {
        let Some(py) = python() else { return };
        let p = prefix("iox-decisions");
        let names = ServiceNames::new(&p, "inst").unwrap();
        let sent = decisions(40);
        let mut peer = Peer::start(
            &py,
            &[
                "decisions",
                "--transport",
                "iceoryx2",
                "--prefix",
                &p,
                "--n",
                &sent.len().to_string(),
            ],
        );
        peer.expect("READY");
        let mut sink = Sink::new(&names).unwrap();
        assert_eq!(
            sink.decision_subscribers(),
            1,
            "the Python gate is subscribed"
        );
        for d in &sent {
            sink.send_decision(d).unwrap();
        }
        let lines = peer.until_end();
        assert_decisions_received(&lines, &sent);
        assert_eq!(peer.finish(), 0);
        assert_eq!(sink.stats().decisions_discarded, 0);
    }

    #[test]
    fn rust_reports_reach_the_python_monitor_decoded() {
        let Some(py) = python() else { return };
        let p = prefix("iox-reports");
        let names = ServiceNames::new(&p, "inst").unwrap();
        let sent = reports();
        let mut peer = Peer::start(
            &py,
            &[
                "reports",
                "--transport",
                "iceoryx2",
                "--prefix",
                &p,
                "--n",
                "2",
            ],
        );
        peer.expect("READY");
        let mut sink = Sink::new(&names).unwrap();
        for r in &sent {
            sink.send_report(r).unwrap();
        }
        assert_reports_received(&peer.until_end(), &sent);
        assert_eq!(peer.finish(), 0);
    }

    #[test]
    fn python_mirror_with_v0_type_name_is_refused_when_it_connects() {
        let Some(py) = python() else { return };
        let p = prefix("iox-v0-client");
        let names = ServiceNames::new(&p, "inst").unwrap();
        let _src = Source::new(&names, WaitMode::BusyPoll).unwrap();
        let mut peer = Peer::start(
            &py,
            &[
                "publish",
                "--transport",
                "iceoryx2",
                "--prefix",
                &p,
                "--type-name-version",
                "0",
            ],
        );
        let line = peer.expect("REFUSED");
        assert!(line.starts_with("REFUSED IncompatibleTypes:"), "{line}");
        assert!(
            line.contains("guvsort.ContourEvent.v0") && line.contains(&names.events),
            "{line}"
        );
        assert_eq!(peer.finish(), 3);
    }

    #[test]
    fn rust_source_is_refused_by_a_v0_service_python_created() {
        let Some(py) = python() else { return };
        let p = prefix("iox-v0-service");
        let names = ServiceNames::new(&p, "inst").unwrap();
        let mut peer = Peer::start(&py, &["hold", "--prefix", &p]);
        peer.expect("READY");
        let err = Source::new(&names, WaitMode::BusyPoll)
            .err()
            .expect("a v0 service must refuse the v1 source");
        assert_eq!(
            err,
            TransportError::IncompatibleTypes {
                service: names.events.clone(),
                type_name: "guvsort.ContourEvent.v2"
            }
        );
        assert_eq!(peer.finish(), 0);
    }

    #[test]
    fn version_0_is_refused_on_both_sides() {
        let Some(py) = python() else { return };
        // Python -> Rust: events with version 0 arrive (same type name) but do not validate.
        let p = prefix("iox-version0-events");
        let names = ServiceNames::new(&p, "inst").unwrap();
        let mut src = Source::new(&names, WaitMode::BusyPoll).unwrap();
        let peer = Peer::start(
            &py,
            &[
                "publish",
                "--transport",
                "iceoryx2",
                "--prefix",
                &p,
                "--n",
                "3",
                "--version",
                "0",
            ],
        );
        let (_, es) = collect(&mut src, 3);
        for e in &es {
            assert_eq!(
                e.validate(),
                Err(WireError::Version {
                    type_name: "guvsort.ContourEvent.v2",
                    got: 0
                })
            );
        }
        assert_eq!(peer.finish(), 0);

        // Rust -> Python: a version-0 decision is refused with its reason, the valid one
        // after it is delivered.
        let p = prefix("iox-version0-decisions");
        let names = ServiceNames::new(&p, "inst").unwrap();
        let mut peer = Peer::start(
            &py,
            &[
                "decisions",
                "--transport",
                "iceoryx2",
                "--prefix",
                &p,
                "--n",
                "2",
            ],
        );
        peer.expect("READY");
        let mut sink = Sink::new(&names).unwrap();
        let good = decisions(1)[0];
        let mut bad = good;
        bad.version = 0;
        sink.send_decision(&bad).unwrap();
        sink.send_decision(&good).unwrap();
        let lines = peer.until_end();
        assert!(
            lines
                .iter()
                .any(|l| l.starts_with("REFUSED guvsort.SortDecision.v2: protocol version 0")),
            "{lines:?}"
        );
        assert_eq!(
            lines.iter().filter(|l| l.starts_with("DECISION ")).count(),
            1
        );
        assert_eq!(lines.last().unwrap(), "END 1 1");
        assert_eq!(peer.finish(), 0);
    }
}

// ---------------------------------------------------------------------------------------
// zenoh (the sorter side listens on loopback, the Python client connects)
// ---------------------------------------------------------------------------------------

mod zenoh {
    use super::*;
    use guvsort::transport::zenoh::{
        Session, SessionConfig, Sink, SinkOptions, Source, SourceOptions,
    };

    const N: u64 = 60;

    fn free_port() -> u16 {
        std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port()
    }

    /// A listening Rust session under a unique prefix, and its endpoint.
    pub(super) fn listening_session(test: &str) -> (String, Session, String) {
        listening(test)
    }

    fn listening(test: &str) -> (String, Session, String) {
        let p = prefix(test);
        let names = ServiceNames::new(&p, "inst").unwrap();
        let ep = format!("tcp/127.0.0.1:{}", free_port());
        let s = Session::open(
            &names,
            &SessionConfig {
                listen: vec![ep.clone()],
                connect: vec![],
                ..Default::default()
            },
        )
        .unwrap();
        (p, s, ep)
    }

    #[test]
    fn python_events_reach_the_rust_source_byte_identical() {
        let Some(py) = python() else { return };
        let (p, session, ep) = listening("zenoh-events");
        let mut src = Source::new(&session, SourceOptions::default()).unwrap();
        let mut peer = Peer::start(
            &py,
            &[
                "publish",
                "--transport",
                "zenoh",
                "--prefix",
                &p,
                "--endpoint",
                &ep,
                "--n",
                &N.to_string(),
            ],
        );
        let (ms, es) = collect(&mut src, N as usize);
        assert_eq!(peer.expect("SENT"), format!("SENT {N}"));
        assert_events_identical(&ms, &es, N);
        let st = src.stats();
        assert_eq!((st.sequence_gaps, st.malformed, st.queue_full), (0, 0, 0));
        assert_eq!(peer.finish(), 0);
    }

    #[test]
    fn rust_decisions_reach_the_python_gate_decoded() {
        let Some(py) = python() else { return };
        let (p, session, ep) = listening("zenoh-decisions");
        let sent = decisions(40);
        let mut sink = Sink::new(
            &session,
            SinkOptions {
                block_when_congested: true,
            },
        )
        .unwrap();
        let mut peer = Peer::start(
            &py,
            &[
                "decisions",
                "--transport",
                "zenoh",
                "--prefix",
                &p,
                "--endpoint",
                &ep,
                "--n",
                &sent.len().to_string(),
            ],
        );
        peer.expect("READY");
        sink.wait_for_decision_subscribers(TIMEOUT).unwrap();
        for d in &sent {
            sink.send_decision(d).unwrap();
        }
        let lines = peer.until_end();
        assert_decisions_received(&lines, &sent);
        assert_eq!(peer.finish(), 0);
    }

    #[test]
    fn rust_reports_reach_the_python_monitor_decoded() {
        let Some(py) = python() else { return };
        let (p, session, ep) = listening("zenoh-reports");
        let sent = reports();
        let mut sink = Sink::new(
            &session,
            SinkOptions {
                block_when_congested: true,
            },
        )
        .unwrap();
        let mut peer = Peer::start(
            &py,
            &[
                "reports",
                "--transport",
                "zenoh",
                "--prefix",
                &p,
                "--endpoint",
                &ep,
                "--n",
                "2",
            ],
        );
        peer.expect("READY");
        sink.wait_for_report_subscribers(TIMEOUT).unwrap();
        for r in &sent {
            sink.send_report(r).unwrap();
        }
        assert_reports_received(&peer.until_end(), &sent);
        assert_eq!(peer.finish(), 0);
    }

    #[test]
    fn version_0_is_refused_on_both_sides() {
        let Some(py) = python() else { return };
        // Python -> Rust: the bytes arrive, the version check refuses them.
        let (p, session, ep) = listening("zenoh-version0-events");
        let mut src = Source::new(&session, SourceOptions::default()).unwrap();
        let peer = Peer::start(
            &py,
            &[
                "publish",
                "--transport",
                "zenoh",
                "--prefix",
                &p,
                "--endpoint",
                &ep,
                "--n",
                "3",
                "--version",
                "0",
            ],
        );
        let (_, es) = collect(&mut src, 3);
        for e in &es {
            assert_eq!(
                e.validate(),
                Err(WireError::Version {
                    type_name: "guvsort.ContourEvent.v2",
                    got: 0
                })
            );
            assert!(matches!(
                ContourEvent::from_bytes(e.as_bytes()),
                Err(WireError::Version { got: 0, .. })
            ));
        }
        assert_eq!(peer.finish(), 0);

        // Rust -> Python: refused with its reason; the valid decision after it arrives.
        let (p, session, ep) = listening("zenoh-version0-decisions");
        let mut sink = Sink::new(
            &session,
            SinkOptions {
                block_when_congested: true,
            },
        )
        .unwrap();
        let mut peer = Peer::start(
            &py,
            &[
                "decisions",
                "--transport",
                "zenoh",
                "--prefix",
                &p,
                "--endpoint",
                &ep,
                "--n",
                "2",
            ],
        );
        peer.expect("READY");
        sink.wait_for_decision_subscribers(TIMEOUT).unwrap();
        let good = decisions(1)[0];
        let mut bad = good;
        bad.version = 0;
        sink.send_decision(&bad).unwrap();
        sink.send_decision(&good).unwrap();
        let lines = peer.until_end();
        assert!(
            lines
                .iter()
                .any(|l| l.starts_with("REFUSED guvsort.SortDecision.v2: protocol version 0")),
            "{lines:?}"
        );
        assert_eq!(
            lines.iter().filter(|l| l.starts_with("DECISION ")).count(),
            1
        );
        assert_eq!(lines.last().unwrap(), "END 1 1");
        assert_eq!(peer.finish(), 0);
    }
}

// ---------------------------------------------------------------------------------------
// The command-line tools: replay (a real .rtdc file) and the example gate
// ---------------------------------------------------------------------------------------

/// The real file with stored contours (8 events), beside the repository.
const REPLAY_FILE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../shared/data/rtdc/mask_contour_reference.rtdc"
);

/// The answer the sorter stand-in gives: even events sorted, odd ones not.
fn answer(e: &ContourEvent) -> SortDecision {
    let mut d = if e.event_index.is_multiple_of(2) {
        SortDecision::new(e, Verdict::Sort, ReasonCode::SORT)
    } else {
        SortDecision::new(e, Verdict::NoSort, ReasonCode::NOT_TARGET)
    };
    d.class = (e.event_index % 2) as i8;
    d.set_ln_k(Some(-2.0 - e.event_index as f64 / 10.0));
    d
}

/// A stand-in for `guvsort serve` (which does not exist yet) over the real transport:
/// receives until `n` events arrived, answering each at once with [`answer`].
fn serve_stand_in(
    src: &mut dyn EventSource,
    sink: &mut dyn DecisionSink,
    n: usize,
) -> (Vec<MeasurementInfo>, Vec<ContourEvent>) {
    let (mut ms, mut es) = (Vec::new(), Vec::new());
    let deadline = Instant::now() + TIMEOUT;
    while es.len() < n {
        assert!(
            Instant::now() < deadline,
            "only {} of {n} events arrived from the replay",
            es.len()
        );
        let before = es.len();
        let ms_before = ms.len();
        src.wait(Duration::from_millis(200), &mut |m| match m {
            Incoming::Measurement(m) => ms.push(m),
            Incoming::Event(e) => es.push(*e),
        })
        .unwrap();
        // As serve does: every MeasurementInfo gets its MeasurementStatus.
        for m in &ms[ms_before..] {
            let rules = guvsort::service::config::MeasurementSection::default();
            let st = guvsort::service::measurement_status(
                m,
                &guvsort::service::resolve_measurement(m, &rules),
            );
            sink.send_status(&st).unwrap();
        }
        for e in &es[before..] {
            sink.send_decision(&answer(e)).unwrap();
        }
    }
    (ms, es)
}

/// What the replay must have sent for the file: the file's own numbers and contours
/// (read independently with `guvsort::io`), indices from 0, increasing timestamps.
fn assert_replay_stream(ms: &[MeasurementInfo], es: &[ContourEvent]) {
    use guvsort::io::RtdcFile;
    let mut f = RtdcFile::open(Path::new(REPLAY_FILE)).unwrap();
    assert_eq!(ms.len(), 1, "one MeasurementInfo, before the events");
    let m = &ms[0];
    m.validate().unwrap();
    let raw = f.meta().clone();
    assert_eq!(m.measurement_id, 1);
    assert_eq!(Some(m.pixel_size_um), raw.pixel_size_um);
    assert_eq!(Some(m.flow_rate_ul_s), raw.flow_rate_ul_s);
    assert_eq!(Some(m.channel_width_um), raw.channel_width_um);
    assert_eq!(
        m.medium(),
        Some(MediumCode::CellCarrier),
        "setup:medium {:?}",
        raw.medium
    );
    assert!(
        raw.temperature_c.is_none() && m.temperature_c.is_nan(),
        "no temperature in the file -> NaN"
    );
    assert!(m.viscosity_mpa_s.is_nan());
    assert_eq!((m.roi_width, m.roi_height), (250, 80));
    assert_eq!(m.instrument_id(), Some("inst"));

    assert_eq!(es.len(), f.len());
    let frames = f.feature("frame").unwrap().expect("events/frame");
    let mut pts = Vec::new();
    for (i, e) in es.iter().enumerate() {
        e.validate().unwrap();
        assert_eq!((e.measurement_id, e.event_index), (1, i as u64));
        if i > 0 {
            assert!(
                e.timestamp_ns > es[i - 1].timestamp_ns,
                "timestamps strictly increase"
            );
        }
        assert_eq!(e.frame as f64, frames[i], "frame of event {i}");
        f.contour(i, &mut pts).unwrap();
        let want: Vec<(u16, u16)> = pts.iter().map(|p| (p.x as u16, p.y as u16)).collect();
        let got: Vec<(u16, u16)> = e.points().iter().map(|p| (p.x, p.y)).collect();
        assert_eq!(got, want, "contour of event {i}");
    }
}

fn assert_replay_summary(line: &str, n: usize) {
    let s: serde_json::Value = serde_json::from_str(line).unwrap_or_else(|e| panic!("{e}: {line}"));
    assert_eq!(s["events_sent"], n);
    assert_eq!(s["decisions"], n, "{s}");
    assert_eq!(s["n_missing"], 0);
    assert_eq!(s["duplicates"], 0);
    assert_eq!(s["refused_decisions"].as_array().unwrap().len(), 0);
    let sorted: Vec<u64> = (0..n as u64).filter(|i| i % 2 == 0).collect();
    assert_eq!(s["sorted_event_indices"], serde_json::json!(sorted));
    assert_eq!(s["verdicts"]["Sort"], sorted.len());
    assert_eq!(s["verdicts"]["NoSort"], n - sorted.len());
    assert_eq!(s["reasons"]["NOT_TARGET"], n - sorted.len());
}

mod tools {
    use super::*;
    use guvsort::transport::{iceoryx2 as iox, zenoh as zen};

    #[test]
    fn replay_over_iceoryx2_publishes_the_file_and_collects_every_decision() {
        let Some(py) = python() else { return };
        let p = prefix("replay-iox");
        let names = ServiceNames::new(&p, "inst").unwrap();
        let mut src = iox::Source::new(&names, iox::WaitMode::EventDriven).unwrap();
        let mut sink = iox::Sink::new(&names).unwrap();
        let mut peer = Peer::module(
            &py,
            "guvsort_client.replay",
            &[
                REPLAY_FILE,
                "--to",
                "iceoryx2",
                "--prefix",
                &p,
                "--instrument",
                "inst",
                "--rate",
                "0",
                "--json",
            ],
        );
        let (ms, es) = serve_stand_in(&mut src, &mut sink, 8);
        assert_replay_stream(&ms, &es);
        assert_replay_summary(&peer.expect("{"), 8);
        assert_eq!(peer.finish(), 0);
    }

    #[test]
    fn replay_over_zenoh_publishes_the_file_and_collects_every_decision() {
        let Some(py) = python() else { return };
        let (p, session, ep) = zenoh::listening_session("replay-zenoh");
        let mut src = zen::Source::new(&session, zen::SourceOptions::default()).unwrap();
        let mut sink = zen::Sink::new(
            &session,
            zen::SinkOptions {
                block_when_congested: true,
            },
        )
        .unwrap();
        let mut peer = Peer::module(
            &py,
            "guvsort_client.replay",
            &[
                REPLAY_FILE,
                "--to",
                "zenoh",
                "--connect",
                &ep,
                "--prefix",
                &p,
                "--instrument",
                "inst",
                "--json",
            ],
        );
        sink.wait_for_decision_subscribers(TIMEOUT).unwrap();
        let (ms, es) = serve_stand_in(&mut src, &mut sink, 8);
        assert_replay_stream(&ms, &es);
        assert_replay_summary(&peer.expect("{"), 8);
        assert_eq!(peer.finish(), 0);
    }

    fn check_gate_output(peer: &mut Peer, sent: &[SortDecision]) {
        let sorts: Vec<&SortDecision> = sent
            .iter()
            .filter(|d| d.verdict == Verdict::Sort.code())
            .collect();
        for d in &sorts {
            let l = peer.expect("SORT ");
            assert!(
                l.starts_with(&format!(
                    "SORT measurement={} event={} class=",
                    d.measurement_id, d.event_index
                )),
                "{l}"
            );
            assert!(l.contains(&format!("ln_k={:.2}", d.ln_k().unwrap())), "{l}");
        }
        let s: serde_json::Value = serde_json::from_str(&peer.expect("{")).unwrap();
        assert_eq!(s["decisions"], sent.len());
        assert_eq!(s["sorted"].as_array().unwrap().len(), sorts.len());
        assert_eq!(s["index_gaps"], 0);
        assert_eq!(s["n_refused"], 0);
        assert_eq!(
            peer.seen.iter().filter(|l| l.starts_with("SORT")).count(),
            0,
            "no SORT line for other verdicts"
        );
    }

    #[test]
    fn gate_over_iceoryx2_triggers_once_per_sort_decision() {
        let Some(py) = python() else { return };
        let p = prefix("gate-iox");
        let names = ServiceNames::new(&p, "inst").unwrap();
        let mut sink = iox::Sink::new(&names).unwrap();
        let sent: Vec<SortDecision> = (0..20).map(|i| answer(&expected_event(i))).collect();
        let mut peer = Peer::module(
            &py,
            "guvsort_client.gate",
            &[
                "--from",
                "iceoryx2",
                "--prefix",
                &p,
                "--instrument",
                "inst",
                "--count",
                "20",
                "--json",
            ],
        );
        let deadline = Instant::now() + TIMEOUT;
        while sink.decision_subscribers() == 0 {
            assert!(Instant::now() < deadline, "the gate did not subscribe");
            std::thread::sleep(Duration::from_millis(10));
        }
        for d in &sent {
            sink.send_decision(d).unwrap();
        }
        check_gate_output(&mut peer, &sent);
        assert_eq!(peer.finish(), 0);
    }

    #[test]
    fn gate_over_zenoh_triggers_once_per_sort_decision() {
        let Some(py) = python() else { return };
        let (p, session, ep) = zenoh::listening_session("gate-zenoh");
        let mut sink = zen::Sink::new(
            &session,
            zen::SinkOptions {
                block_when_congested: true,
            },
        )
        .unwrap();
        let sent: Vec<SortDecision> = (0..20).map(|i| answer(&expected_event(i))).collect();
        let mut peer = Peer::module(
            &py,
            "guvsort_client.gate",
            &[
                "--from",
                "zenoh",
                "--connect",
                &ep,
                "--prefix",
                &p,
                "--instrument",
                "inst",
                "--count",
                "20",
                "--json",
            ],
        );
        sink.wait_for_decision_subscribers(TIMEOUT).unwrap();
        for d in &sent {
            sink.send_decision(d).unwrap();
        }
        check_gate_output(&mut peer, &sent);
        assert_eq!(peer.finish(), 0);
    }
}

/// The ten-line example in `clients/python/README.md` runs as written against the Rust
/// iceoryx2 transport (with a sorter stand-in), so the README cannot rot.
#[test]
fn readme_example_runs_against_the_rust_transport() {
    let Some(py) = python() else { return };
    let readme = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("clients/python/README.md"),
    )
    .unwrap();
    let after = &readme[readme.find("## Hooking up").expect("README section")..];
    let start = after.find("```python\n").unwrap() + "```python\n".len();
    let snippet = &after[start..start + after[start..].find("```").unwrap()];
    // A unique instrument instead of the README's, so that parallel runs do not meet.
    let instrument = format!("readme-{}", std::process::id());
    let snippet = snippet.replace("\"acc-7\"", &format!("{instrument:?}"));
    let n = 12u64;
    let program = format!(
        "import numpy as np, time\n\
         def camera_events():\n    for i in range({n}):\n        yield np.array([[10 + i, 20], [11 + i, 21], [12 + i, 20]]), 1000 + i, i\n\
         fired = []\nfire_gate = fired.append\n\
         {snippet}\
         deadline = time.monotonic() + 30\n\
         while len(fired) < {sorted} and time.monotonic() < deadline:\n    \
             fired += [d.event_index for d in gate.wait(0.1) if d.verdict == wire.Verdict.Sort]\n\
         print('FIRED', fired, flush=True)\n\
         import sys; sys.stdin.readline()\n",
        sorted = n.div_ceil(2)
    );
    let dir = tempfile::tempdir().unwrap();
    let script = dir.path().join("readme_example.py");
    std::fs::write(&script, program).unwrap();

    use guvsort::transport::iceoryx2::{Sink, Source, WaitMode};
    let names = ServiceNames::new(guvsort::transport::DEFAULT_PREFIX, &instrument).unwrap();
    let mut src = Source::new(&names, WaitMode::EventDriven).unwrap();
    let mut sink = Sink::new(&names).unwrap();
    let mut peer = Peer::spawn(&py, &[script.to_str().unwrap()]);
    let (ms, es) = serve_stand_in(&mut src, &mut sink, n as usize);
    assert_eq!(ms.len(), 1);
    assert_eq!(ms[0].medium(), Some(MediumCode::CellCarrierB));
    assert_eq!(
        es.iter().map(|e| e.event_index).collect::<Vec<_>>(),
        (0..n).collect::<Vec<_>>()
    );
    let want: Vec<String> = (0..n)
        .filter(|i| i % 2 == 0)
        .map(|i| i.to_string())
        .collect();
    assert_eq!(peer.expect("FIRED"), format!("FIRED [{}]", want.join(", ")));
    assert_eq!(peer.finish(), 0);
}
