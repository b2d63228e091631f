//! Faults on the live path (robustness issue), loopback only, with the `guvsort` binary
//! as separate processes so that they can be SIGKILLed / SIGSTOPped:
//!
//! 1. the replayer is SIGKILLed mid-stream and another one starts: serve notices (its
//!    periodic `EventSource::maintain` removes the dead iceoryx2 node and sees the
//!    publisher count fall), keeps its model and counters, and decides the new
//!    replayer's events with the model learned before the kill (no second warm-up);
//!    every event the killed replayer got out (seen by an independent tap subscriber)
//!    is decided exactly once; a third replayer under the killed one's measurement id,
//!    with indices from 0 again, gets DUPLICATE_INDEX exactly for the indices already
//!    decided and normal decisions after them;
//! 2. one gate stops reading (SIGSTOP) and another is SIGKILLed mid-run: the replayer
//!    still gets every decision, and serve counts the copies it could not give the
//!    stopped gate (`decisions_discarded`, RECEIVER_FULL) — exactly what that gate did
//!    not receive, at least;
//! 3. serve sorts over iceoryx2 and sends reports over zenoh to a peer it connects to
//!    (standing in for a router); the peer is SIGKILLed and restarted on the same port:
//!    no decision is lost during the outage and reports arrive again after it, up to the
//!    final one.
//!
//! Every test has its own iceoryx2 service prefix (pid + test), its own free TCP port,
//! bounded waits only (no timing assertion), and the tests of this file run one at a
//! time (a shared 2-core machine; and iceoryx2 dead-node cleanup is host-wide).
#![cfg(all(feature = "iceoryx2", feature = "zenoh"))]

use guvsort::client::{self, Client, ClientTransport, Rate, ReplayOptions};
use guvsort::transport::iceoryx2::{DecisionSubscriber, EventPublisher, Sink, Source, WaitMode};
use guvsort::transport::{EventSource, Incoming, ServiceNames};
use guvsort_proto::ReasonCode;
use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

const INSTRUMENT: &str = "faults";
const TIMEOUT: Duration = Duration::from_secs(60);
const WARMUP: u64 = 500;

static SERIAL: Mutex<()> = Mutex::new(());

fn prefix(test: &str) -> String {
    format!("guvsort-test/{}-{}", std::process::id(), test)
}

fn names(prefix: &str) -> ServiceNames {
    ServiceNames::new(prefix, INSTRUMENT).unwrap()
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A child process whose stdout and stderr lines are collected by two threads; killed
/// (SIGKILL) when dropped if still running.
struct Proc {
    name: String,
    child: Child,
    out: Arc<Mutex<Vec<String>>>,
    err: Arc<Mutex<Vec<String>>>,
}

impl Proc {
    fn spawn(name: &str, args: &[&str]) -> Proc {
        let mut child = Command::new(env!("CARGO_BIN_EXE_guvsort"))
            .args(args)
            .env("IOX2_LOG_LEVEL", "Error")
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("{name}: cannot spawn guvsort {args:?}: {e}"));
        let collect = |r: Box<dyn std::io::Read + Send>| {
            let v = Arc::new(Mutex::new(Vec::new()));
            let w = Arc::clone(&v);
            std::thread::spawn(move || {
                for l in BufReader::new(r).lines().map_while(Result::ok) {
                    w.lock().unwrap().push(l);
                }
            });
            v
        };
        let out = collect(Box::new(child.stdout.take().unwrap()));
        let err = collect(Box::new(child.stderr.take().unwrap()));
        Proc {
            name: name.into(),
            child,
            out,
            err,
        }
    }

    fn signal(&self, sig: libc::c_int) {
        // SAFETY: kill(2) on our own child's pid.
        let r = unsafe { libc::kill(self.child.id() as libc::pid_t, sig) };
        assert_eq!(r, 0, "{}: kill({sig}) failed", self.name);
    }

    fn stderr_count(&self, needle: &str) -> usize {
        self.err
            .lock()
            .unwrap()
            .iter()
            .filter(|l| l.contains(needle))
            .count()
    }

    /// Waits until `needle` is on more than `before` lines of stderr.
    fn wait_stderr(&self, needle: &str, before: usize) {
        let deadline = Instant::now() + TIMEOUT;
        while self.stderr_count(needle) <= before {
            if Instant::now() >= deadline {
                let said = self.err.lock().unwrap().join("\n");
                panic!("timed out after {TIMEOUT:?} waiting for {needle:?} on the stderr of {}, which says:\n{said}", self.name);
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    fn stdout_lines(&self) -> Vec<String> {
        self.out.lock().unwrap().clone()
    }

    /// Waits for exit (bounded), then for the output threads; the status and stdout.
    fn finish(mut self) -> (std::process::ExitStatus, String, String) {
        let deadline = Instant::now() + TIMEOUT;
        let status = loop {
            if let Some(s) = self.child.try_wait().unwrap() {
                break s;
            }
            assert!(
                Instant::now() < deadline,
                "{} did not exit within {TIMEOUT:?}; stderr: {}",
                self.name,
                self.err.lock().unwrap().join("\n")
            );
            std::thread::sleep(Duration::from_millis(20));
        };
        // The pipes close with the process; give the readers a moment to take the rest.
        std::thread::sleep(Duration::from_millis(200));
        let out = self.out.lock().unwrap().join("\n");
        let err = self.err.lock().unwrap().join("\n");
        (status, out, err)
    }

    /// Waits for exit and parses stdout as one JSON document.
    fn json(self) -> serde_json::Value {
        let name = self.name.clone();
        let (status, out, err) = self.finish();
        assert!(
            status.success(),
            "{name} exited with {status}; stderr:\n{err}"
        );
        serde_json::from_str(&out)
            .unwrap_or_else(|e| panic!("{name}: stdout is not JSON ({e}):\n{out}\nstderr:\n{err}"))
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if matches!(self.child.try_wait(), Ok(None)) {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

fn wait_for(what: &str, mut cond: impl FnMut() -> bool) {
    let deadline = Instant::now() + TIMEOUT;
    while !cond() {
        assert!(
            Instant::now() < deadline,
            "timed out after {TIMEOUT:?} waiting for {what}"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// A simulated `mixed` measurement as an .rtdc file for `guvsort replay`.
fn simulated(dir: &Path, n: usize) -> PathBuf {
    let p = dir.join("mixed.rtdc");
    let o = Command::new(env!("CARGO_BIN_EXE_guvsort"))
        .args([
            "simulate",
            "--scene",
            "mixed",
            "--events",
            &n.to_string(),
            "--seed",
            "1",
            "--out",
            p.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "simulate: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    p
}

/// The scene config of these tests: iceoryx2 in and out (event-driven), 3 components,
/// warm-up fitted in the background (as by default), no deadline (a loaded machine must not turn decisions into
/// DEADLINE), reports every 200 ms; `extra` is appended (more sections).
fn scene(dir: &Path, prefix: &str, reports: &str, extra: &str) -> PathBuf {
    let text = format!(
        "instrument = \"{INSTRUMENT}\"\n[transport]\ninput = \"iceoryx2\"\ndecisions = [\"iceoryx2\"]\nreports = [{reports}]\nwait = \"event\"\nservice_prefix = \"{prefix}\"\n[mixture]\ncomponents = {{ fixed = 3 }}\n[warmup]\nevents = {WARMUP}\nbackground = true\n[policy]\ndeadline_us = 0\n[population]\nreport_interval_ms = 200\n{extra}"
    );
    let p = dir.join("scene.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn serve(cfg: &Path) -> Proc {
    Proc::spawn(
        "serve",
        &["serve", "--config", cfg.to_str().unwrap(), "--json"],
    )
}

/// Waits until `n` subscribers (serve and any taps) are on `…/events`, by looking from
/// a publisher that is dropped again.
fn wait_for_event_subscribers(names: &ServiceNames, n: usize) {
    let p = EventPublisher::new(names).expect("probe publisher");
    p.wait_for_subscribers(n, TIMEOUT)
        .unwrap_or_else(|e| panic!("serve did not subscribe: {e}"));
}

/// Waits until `n` subscribers (gates, taps) are on `…/decisions`.
fn wait_for_decision_subscribers(names: &ServiceNames, n: usize) {
    let s = Sink::new(names).expect("probe decision publisher");
    wait_for(&format!("{n} decision subscribers"), || {
        s.decision_subscribers() >= n
    });
}

/// Removes the nodes a killed process of this test left (node creation cleans up).
fn clean_nodes(names: &ServiceNames) {
    drop(DecisionSubscriber::new(names).expect("cleanup node"));
}

fn u(v: &serde_json::Value, path: &str) -> u64 {
    v.pointer(path)
        .and_then(serde_json::Value::as_u64)
        .unwrap_or(0)
}

/// serve's JSON summary: `events_in == decisions + drops`; returns (events_in, drops).
/// Replays `contours` from this process: the first pass flow-controlled (at most 32
/// in flight: a slow debug serve during the warm-up holds it back instead
/// of overflowing serve's buffer), then `loops − 1` passes paced at 1000/s under a
/// second measurement id (its indices start at 0 again).
fn warm_then_paced(
    names: ServiceNames,
    meta: &guvsort::measurement::RawMeta,
    contours: &[Vec<guvsort::geometry::Point>],
    loops: usize,
) -> (client::ReplayStats, client::ReplayStats) {
    let c = Client::open(ClientTransport::Iceoryx2, names).unwrap();
    let mut feeder = c.feeder(true).unwrap();
    let mut decisions = c.decisions().unwrap();
    feeder.wait_for_sorter(TIMEOUT).unwrap();
    let run = |id: u32, rate: Rate, loops: usize, feeder: &mut _, decisions: &mut _| {
        client::replay(
            contours,
            &client::measurement_info(id, meta, INSTRUMENT),
            feeder,
            decisions,
            &ReplayOptions {
                rate,
                loops,
                measurement_id: id,
                drain_timeout: TIMEOUT,
            },
        )
        .unwrap()
    };
    let warm = run(1, Rate::Max { window: 32 }, 1, &mut feeder, &mut decisions);
    let paced = run(2, Rate::Hz(1000.0), loops - 1, &mut feeder, &mut decisions);
    (warm, paced)
}

/// The two replays of a test (flow-controlled first pass, then paced) together.
struct Tot {
    sent: u64,
    decisions: u64,
    missing: u64,
    duplicates: u64,
    unexpected: u64,
}

impl Tot {
    fn of((a, b): (client::ReplayStats, client::ReplayStats)) -> Tot {
        Tot {
            sent: a.sent + b.sent,
            decisions: a.decisions + b.decisions,
            missing: a.missing + b.missing,
            duplicates: a.duplicates + b.duplicates,
            unexpected: a.unexpected + b.unexpected,
        }
    }
}

fn check_serve(s: &serde_json::Value) -> (u64, u64) {
    let (events, decisions, drops) = (u(s, "/events_in"), u(s, "/decisions"), u(s, "/drops"));
    assert_eq!(
        events,
        decisions + drops,
        "serve summary: events_in {events} != decisions {decisions} + drops {drops}: {s}"
    );
    let by_reason: u64 = s["decisions_by_reason"].as_object().map_or(0, |m| {
        m.values().filter_map(serde_json::Value::as_u64).sum()
    });
    assert_eq!(
        by_reason, decisions,
        "serve summary: decisions_by_reason does not add up: {s}"
    );
    let by_drop: u64 = s["drops_by_reason"].as_object().map_or(0, |m| {
        m.values().filter_map(serde_json::Value::as_u64).sum()
    });
    assert_eq!(
        by_drop, drops,
        "serve summary: drops_by_reason does not add up: {s}"
    );
    (events, drops)
}

/// Everything seen on `…/events` and `…/decisions` by an independent subscriber pair.
#[derive(Default)]
struct Seen {
    /// measurement id → event indices in arrival order.
    events: BTreeMap<u32, Vec<u64>>,
    /// (measurement id, index) → decisions (reason codes) for it.
    decisions: BTreeMap<(u32, u64), Vec<u16>>,
    tap_gaps: u64,
}

fn tap(
    names: &ServiceNames,
    stop: Arc<AtomicBool>,
) -> (std::thread::JoinHandle<Seen>, Arc<AtomicU64>) {
    let progress = Arc::new(AtomicU64::new(0));
    let p = Arc::clone(&progress);
    let names = names.clone();
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let h = std::thread::spawn(move || {
        // iceoryx2 ports are not Send: made on the thread that uses them.
        let mut src = Source::new(&names, WaitMode::BusyPoll).expect("tap source");
        let mut dec = DecisionSubscriber::new(&names).expect("tap decisions");
        ready_tx.send(()).unwrap();
        let mut seen = Seen::default();
        while !stop.load(Ordering::Relaxed) {
            let a = src
                .poll(&mut |m| {
                    if let Incoming::Event(e) = m {
                        seen.events
                            .entry(e.measurement_id)
                            .or_default()
                            .push(e.event_index);
                    }
                })
                .expect("tap receive");
            let b = dec
                .poll(|d| {
                    seen.decisions
                        .entry((d.measurement_id, d.event_index))
                        .or_default()
                        .push(d.reason)
                })
                .expect("tap decisions");
            p.store(seen.decisions.len() as u64, Ordering::Relaxed);
            if a + b == 0 {
                std::thread::yield_now();
            }
        }
        seen.tap_gaps = src.stats().sequence_gaps;
        seen
    });
    ready_rx.recv_timeout(TIMEOUT).expect("the tap starts");
    (h, progress)
}

#[test]
fn replayer_killed_and_restarted_keeps_the_model_and_every_event_is_decided_once() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let prefix = prefix("replay-kill");
    let names = names(&prefix);
    let file = simulated(dir.path(), 2000);
    let cfg = scene(dir.path(), &prefix, "", "");
    let serve = serve(&cfg);
    let stop = Arc::new(AtomicBool::new(false));
    let (tap, progress) = tap(&names, Arc::clone(&stop));
    wait_for_event_subscribers(&names, 2);

    let replay_args = |mid: &str, loops: &str, rate: &str| -> Vec<String> {
        [
            "replay",
            file.to_str().unwrap(),
            "--to",
            "iceoryx2",
            "--rate",
            rate,
            "--window",
            "32",
            "--loop",
            loops,
            "--measurement-id",
            mid,
            "--instrument",
            INSTRUMENT,
            "--service-prefix",
            &prefix,
            "--timeout",
            "30",
            "--json",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect()
    };
    // Paced slowly (250/s, later 500/s): a debug serve on a loaded machine must keep
    // up without flow control (at 2000/s, with an in-line warm-up fit, ~240 events were
    // lost, counted as SEQUENCE_GAP), and so must the tap (a flow-controlled replayer
    // outran it). Killed mid-stream, past the warm-up, once serve has seen it as a
    // publisher.
    let a1 = replay_args("1", "20", "250");
    let (up, down) = ("event publishers 0 -> 1", "event publishers 1 -> 0");
    let (up0, down0) = (serve.stderr_count(up), serve.stderr_count(down));
    let r1 = Proc::spawn(
        "replay 1",
        &a1.iter().map(String::as_str).collect::<Vec<_>>(),
    );
    serve.wait_stderr(up, up0);
    wait_for("800 decisions of the first replayer", || {
        progress.load(Ordering::Relaxed) >= 800
    });
    r1.signal(libc::SIGKILL);
    let (status, _, _) = r1.finish();
    assert!(!status.success(), "replay 1 should have been killed");
    serve.wait_stderr(down, down0);

    // The second replayer: a fresh measurement id (its indices start at 0 again, which
    // under id 1 would be DUPLICATE_INDEX).
    let a2 = replay_args("2", "1", "500");
    let r2 = Proc::spawn(
        "replay 2",
        &a2.iter().map(String::as_str).collect::<Vec<_>>(),
    )
    .json();
    assert_eq!(
        (
            u(&r2, "/sent"),
            u(&r2, "/decisions"),
            u(&r2, "/missing"),
            u(&r2, "/duplicates"),
            u(&r2, "/unexpected")
        ),
        (2000, 2000, 0, 0, 0),
        "replay 2: {r2}"
    );
    assert_eq!(u(&r2, "/by_reason/WARMUP"), 0, "the restarted replayer's events must be decided with the model learned before the kill: {r2}");
    // A third replayer under the killed one's measurement id, indices from 0 again:
    // those at or below the last decided index are DUPLICATE_INDEX (decided, rejected),
    // the rest are decided as usual.
    let a3 = replay_args("1", "1", "500");
    let r3 = Proc::spawn(
        "replay 3",
        &a3.iter().map(String::as_str).collect::<Vec<_>>(),
    )
    .json();
    assert_eq!(
        (
            u(&r3, "/sent"),
            u(&r3, "/decisions"),
            u(&r3, "/missing"),
            u(&r3, "/duplicates")
        ),
        (2000, 2000, 0, 0),
        "replay 3: {r3}"
    );
    // Let the tap take the last decisions before it stops.
    std::thread::sleep(Duration::from_millis(300));
    serve.signal(libc::SIGTERM);
    let s = serve.json();
    stop.store(true, Ordering::Relaxed);
    let seen = tap.join().unwrap();
    clean_nodes(&names);

    let m1 = seen.events.get(&1).cloned().unwrap_or_default();
    // The killed replayer's events, then the third replayer's from index 0.
    let k = m1
        .windows(2)
        .position(|w| w[1] <= w[0])
        .map_or(m1.len(), |p| p + 1) as u64;
    assert_eq!(
        seen.tap_gaps, 0,
        "the tap itself lost events; the test cannot count what the replayer got out"
    );
    assert_eq!(m1, (0..k).chain(0..2000).collect::<Vec<_>>(), "measurement 1 as the tap saw it: not 0..{k} (killed replayer) then 0..2000 (third replayer)");
    assert!(k >= 800, "only {k} events from the killed replayer");
    let (events_in, drops) = check_serve(&s);
    println!("replay kill: killed replayer got {k} events out, restarted replayers 2000 (new id) + 2000 (same id, {} DUPLICATE_INDEX); serve events_in {events_in}, drops {drops}, publishers_lost {}, dead_nodes_cleaned {}", u(&s, "/decisions_by_reason/DUPLICATE_INDEX"), u(&s, "/publishers_lost"), u(&s, "/dead_nodes_cleaned"));
    assert_eq!(
        events_in,
        k + 4000,
        "serve took {events_in} events, the replayers got {k} + 2000 + 2000 out: {s}"
    );
    assert_eq!(drops, 0, "flow-controlled replays lose nothing: {s}");
    let dup = ReasonCode::DUPLICATE_INDEX.code();
    for i in 0..k.max(2000) {
        let d = seen.decisions.get(&(1, i)).cloned().unwrap_or_default();
        // Index i: once from the killed replayer (i < k), once from the third (i < 2000).
        let expect = usize::from(i < k) + usize::from(i < 2000);
        assert_eq!(
            d.len(),
            expect,
            "measurement 1 event {i}: {} decisions, expected {expect}",
            d.len()
        );
        if i < k {
            assert_ne!(
                d[0], dup,
                "event {i} of the killed replayer rejected as a duplicate"
            );
        }
        if i < 2000 {
            let third = *d.last().unwrap();
            assert_eq!(
                third == dup,
                i < k,
                "third replayer's event {i}: reason {third}, last index decided before was {}",
                k - 1
            );
            assert_ne!(third, ReasonCode::WARMUP.code());
        }
    }
    assert_eq!(
        u(&s, "/decisions_by_reason/DUPLICATE_INDEX"),
        k.min(2000),
        "{s}"
    );
    for i in 0..2000 {
        let d = seen.decisions.get(&(2, i)).map_or(0, Vec::len);
        assert_eq!(
            d, 1,
            "event {i} of the restarted replayer got {d} decisions"
        );
    }
    assert_eq!(
        seen.decisions.len() as u64,
        k.max(2000) + 2000,
        "decisions for events nobody sent"
    );
    // One warm-up, in the killed replayer's events (the fit runs in the background, so
    // the events decided while it runs are WARMUP too).
    let warmups = u(&s, "/decisions_by_reason/WARMUP");
    assert!(
        warmups >= WARMUP && warmups <= k,
        "{warmups} WARMUP decisions, expected {WARMUP}..={k}: {s}"
    );
    let m1_warmup = (0..k)
        .filter(|&i| seen.decisions[&(1, i)][0] == ReasonCode::WARMUP.code())
        .count() as u64;
    assert_eq!(
        m1_warmup, warmups,
        "WARMUP decisions outside the killed replayer's events"
    );
    let m2_warmup = (0..2000)
        .filter(|&i| seen.decisions[&(2, i)][0] == ReasonCode::WARMUP.code())
        .count();
    assert_eq!(m2_warmup, 0);
    assert!(
        u(&s, "/publishers_lost") >= 1,
        "serve did not notice the killed replayer: {s}"
    );
}

#[test]
fn stopped_and_killed_gates_never_hold_up_decisions_and_discards_are_counted() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let prefix = prefix("gate-faults");
    let names = names(&prefix);
    let cfg = scene(dir.path(), &prefix, "", "");
    let serve = serve(&cfg);
    let gate_args = [
        "gate",
        "--from",
        "iceoryx2",
        "--quiet",
        "--json",
        "--idle-timeout",
        "3",
        "--poll-us",
        "200",
        // Flow-controlled decisions come at once; a second of delay leaves none late.
        "--delay-us",
        "1000000",
        "--mode",
        "yield",
        "--instrument",
        INSTRUMENT,
        "--service-prefix",
        &prefix,
    ];
    let stopped = Proc::spawn("gate (stopped)", &gate_args);
    let killed = Proc::spawn("gate (killed)", &gate_args);
    let stop = Arc::new(AtomicBool::new(false));
    let (tap, progress) = tap(&names, Arc::clone(&stop));
    wait_for_event_subscribers(&names, 2);
    wait_for_decision_subscribers(&names, 3);
    // Both gates are in their receive loop (connected for iceoryx2's back-pressure).
    std::thread::sleep(Duration::from_millis(500));

    let sim = guvsort::simulate::simulate(guvsort::simulate::Scene::Mixed, 2000, 1);
    let contours: Vec<_> = sim.events.iter().map(|e| e.contour.clone()).collect();
    const LOOPS: usize = 4;
    let n = (contours.len() * LOOPS) as u64;
    let rnames = names.clone();
    // Paced (2000/s): the faults happen while decisions keep being asked for.
    let replay = std::thread::spawn(move || warm_then_paced(rnames, &sim.meta, &contours, LOOPS));
    wait_for("1000 decisions", || {
        progress.load(Ordering::Relaxed) >= 1000
    });
    stopped.signal(libc::SIGSTOP);
    killed.signal(libc::SIGKILL);
    let st = Tot::of(replay.join().unwrap());
    stopped.signal(libc::SIGCONT);
    let g = stopped.json();
    let (kstatus, _, _) = killed.finish();
    assert!(!kstatus.success());
    serve.signal(libc::SIGTERM);
    let s = serve.json();
    stop.store(true, Ordering::Relaxed);
    let seen = tap.join().unwrap();
    clean_nodes(&names);

    let (events_in, drops) = check_serve(&s);
    let got_stopped = u(&g, "/decisions");
    let discarded = u(&s, "/decisions_discarded");
    println!("gate faults: {n} events, replayer got {} decisions ({} missing); serve events_in {events_in}, drops {drops}, decisions_discarded {discarded} (RECEIVER_FULL {}), dead_nodes_cleaned {}; stopped gate received {got_stopped}; tap {}", st.decisions, st.missing, u(&s, "/decisions_discarded_by_reason/RECEIVER_FULL"), u(&s, "/dead_nodes_cleaned"), seen.decisions.len());
    assert_eq!(st.sent, n);
    assert_eq!(events_in, n, "serve: {s}");
    // Whatever serve had to drop (an overloaded machine) is counted; every other event
    // reached the replayer: the gates held nothing up.
    assert_eq!(
        st.missing, drops,
        "replayer missing {} vs serve drops {drops}: {s}",
        st.missing
    );
    assert_eq!((st.duplicates, st.unexpected), (0, 0));
    assert_eq!(
        seen.decisions.len() as u64,
        st.decisions,
        "the tap saw another number of decisions than the replayer"
    );
    assert!(
        got_stopped < st.decisions,
        "the stopped gate received all {got_stopped} decisions: it was not stopped"
    );
    // Every decision the stopped gate did not get was discarded for it and counted (the
    // killed gate's discards, before serve removed its dead node, come on top).
    assert!(discarded >= st.decisions - got_stopped, "serve counted {discarded} discarded decision copies, the stopped gate alone missed {}: serve {s}; stopped gate {g}", st.decisions - got_stopped);
    println!(
        "gate faults: discards for the killed gate: {}",
        discarded - (st.decisions - got_stopped)
    );
    assert_eq!(
        u(&s, "/decisions_discarded_by_reason/RECEIVER_FULL"),
        discarded
    );
}

#[test]
fn zenoh_peer_for_reports_killed_and_restarted_sorting_goes_on_and_reports_resume() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let prefix = prefix("zenoh-outage");
    let names = names(&prefix);
    let ep = format!("tcp/127.0.0.1:{}", free_port());
    // serve connects to the endpoint (as to a router); the monitor listens there.
    let cfg = scene(
        dir.path(),
        &prefix,
        "\"zenoh\"",
        &format!("[zenoh]\nconnect = [\"{ep}\"]\n"),
    );
    let monitor_args = [
        "monitor",
        "--from",
        "zenoh",
        "--json",
        "--listen",
        &ep,
        "--instrument",
        INSTRUMENT,
        "--service-prefix",
        &prefix,
    ];
    let m1 = Proc::spawn("monitor 1", &monitor_args);
    let serve = serve(&cfg);
    wait_for_event_subscribers(&names, 1);
    let reports = |p: &Proc| -> Vec<serde_json::Value> {
        p.stdout_lines()
            .iter()
            .filter_map(|l| serde_json::from_str(l).ok())
            .collect()
    };

    let sim = guvsort::simulate::simulate(guvsort::simulate::Scene::Mixed, 2000, 1);
    let contours: Vec<_> = sim.events.iter().map(|e| e.contour.clone()).collect();
    const LOOPS: usize = 6;
    let n = (contours.len() * LOOPS) as u64;
    let rnames = names.clone();
    let stop = Arc::new(AtomicBool::new(false));
    let (tap, tap_progress) = tap(&names, Arc::clone(&stop));
    let replay = std::thread::spawn(move || warm_then_paced(rnames, &sim.meta, &contours, LOOPS));
    wait_for("monitor 1 to get 2 reports with events", || {
        reports(&m1)
            .iter()
            .filter(|r| u(r, "/events_in") > 0)
            .count()
            >= 2
    });
    m1.signal(libc::SIGKILL);
    let (st1, _, _) = m1.finish();
    assert!(!st1.success());
    let at_kill = tap_progress.load(Ordering::Relaxed);
    // The outage: serve keeps deciding over iceoryx2.
    wait_for("2000 decisions during the zenoh outage", || {
        tap_progress.load(Ordering::Relaxed) >= at_kill + 2000
    });
    let at_restart = tap_progress.load(Ordering::Relaxed);
    let m2 = Proc::spawn("monitor 2", &monitor_args);
    wait_for("monitor 2 to get a report after the outage", || {
        reports(&m2)
            .iter()
            .any(|r| u(r, "/events_in") >= at_restart)
    });
    let st = Tot::of(replay.join().unwrap());
    serve.signal(libc::SIGTERM);
    let s = serve.json();
    let (events_in, drops) = check_serve(&s);
    // The final report (sent at shutdown) reaches the restarted monitor.
    wait_for("monitor 2 to get the final report", || {
        reports(&m2).iter().any(|r| u(r, "/events_in") == events_in)
    });
    let got = reports(&m2);
    m2.signal(libc::SIGTERM);
    let _ = m2.finish();
    stop.store(true, Ordering::Relaxed);
    let seen = tap.join().unwrap();
    clean_nodes(&names);

    println!("zenoh outage: {n} events; decisions at kill {at_kill}, at restart {at_restart}; replayer {} decisions, {} missing; serve events_in {events_in}, drops {drops}, reports_sent {}; restarted monitor got {} reports, first events_in {}", st.decisions, st.missing, u(&s, "/reports_sent"), got.len(), got.first().map_or(0, |r| u(r, "/events_in")));
    assert_eq!(st.sent, n);
    assert_eq!(events_in, n, "serve: {s}");
    assert_eq!(
        st.missing, drops,
        "replayer missing {} vs serve drops {drops}",
        st.missing
    );
    // As in the gate test: whatever serve had to drop is counted, under its reason (on
    // an overloaded machine a paced stream, which nothing holds back, can overrun
    // serve's 128-event buffer; runs on a quiet machine drop nothing).
    assert_eq!(
        u(&s, "/drops_by_reason/SEQUENCE_GAP"),
        drops,
        "drops under another reason: {s}"
    );
    // (The tap only measures progress: on a loaded machine its own decision buffer may
    // overflow, which serve counts as discarded copies; the replayer's count is the one.)
    println!(
        "zenoh outage: tap saw {} decisions, serve discarded {} copies",
        seen.decisions.len(),
        u(&s, "/decisions_discarded")
    );
    assert!(
        seen.decisions.len() as u64 + u(&s, "/decisions_discarded") >= n - drops,
        "tap decisions + discarded copies < {n} − {drops} dropped: {s}"
    );
    for r in &got {
        assert_eq!(
            u(r, "/events_in"),
            u(r, "/decisions") + u(r, "/drops"),
            "report: events_in != decisions + drops: {r}"
        );
    }
}
