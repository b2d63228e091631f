//! The sort gate's outputs end to end (issue 14): serial records on a pseudo-terminal,
//! `guvsort gate` fed by a sorter-side publisher over iceoryx2 and zenoh, its
//! `…/triggers` received by a DAQ-side subscriber and decoded by the Python mirror.
//! Every decision the gate read is fired, late, aborted, not a target or dropped.

use guvsort::gate::config::SerialFormat;
use guvsort::gate::output::SerialSink;
use guvsort::gate::quality::Scripted;
use guvsort::gate::{
    run, Mode, Outputs, RunOptions, Scheduler, Simulated, Timing, WaitSetting, Waiting,
};
use guvsort::transport::ServiceNames;
use guvsort_proto::{ContourEvent, GateTrigger, ReasonCode, SortDecision, Verdict};
use std::io::Read;
use std::os::fd::{FromRawFd, OwnedFd};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const US: u64 = 1_000;
const MS: u64 = 1_000_000;

fn decision(i: u64, sort: bool, acq_ns: u64) -> SortDecision {
    let e = ContourEvent::new(1, i, acq_ns, i);
    let (v, r) = if sort {
        (Verdict::Sort, ReasonCode::SORT)
    } else {
        (Verdict::NoSort, ReasonCode::NOT_TARGET)
    };
    let mut d = SortDecision::new(&e, v, r);
    d.class = if sort { 2 } else { 1 };
    d
}

/// A pseudo-terminal pair: (master, slave path). The slave stays open in `_slave` so
/// the master reads do not end while the gate reopens it.
struct Pty {
    master: std::fs::File,
    _slave: OwnedFd,
    path: String,
}

fn pty() -> Pty {
    let (mut m, mut s) = (-1, -1);
    // SAFETY: openpty writes two descriptors we then own; null name/termios/winsize.
    let r = unsafe {
        libc::openpty(
            &mut m,
            &mut s,
            std::ptr::null_mut(),
            std::ptr::null(),
            std::ptr::null(),
        )
    };
    assert_eq!(r, 0, "openpty: {}", std::io::Error::last_os_error());
    // SAFETY: ttyname returns a static buffer for our open slave descriptor.
    let path = unsafe { std::ffi::CStr::from_ptr(libc::ttyname(s)) }
        .to_string_lossy()
        .into_owned();
    Pty {
        // SAFETY: both descriptors are fresh and ours alone.
        master: unsafe { std::fs::File::from_raw_fd(m) },
        _slave: unsafe { OwnedFd::from_raw_fd(s) },
        path,
    }
}

/// Reads `n` bytes from the master within `timeout` (on a thread of its own).
fn read_master(p: &Pty, n: usize, timeout: Duration) -> Vec<u8> {
    let mut f = p.master.try_clone().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut got = vec![0u8; n];
        let r = f.read_exact(&mut got).map(|()| got);
        let _ = tx.send(r);
    });
    rx.recv_timeout(timeout)
        .unwrap_or_else(|_| panic!("fewer than {n} bytes on the pty within {timeout:?}"))
        .unwrap()
}

#[test]
fn serial_records_arrive_complete_and_in_fire_order_on_a_pty() {
    for format in [SerialFormat::Text, SerialFormat::Binary] {
        let p = pty();
        // Targets acquired out of order (read order 4, 0, 3, 1, 2), one non-target.
        let acq = [1000, 1300, 1600, 1900, 2200].map(|t| t * US);
        let order = [4_usize, 0, 3, 1, 2];
        let mut items: Vec<(u64, SortDecision)> = order
            .iter()
            .enumerate()
            .map(|(k, &i)| {
                (
                    500 * US + k as u64 * 10 * US,
                    decision(i as u64, true, acq[i]),
                )
            })
            .collect();
        items.push((600 * US, decision(9, false, 5 * MS)));
        let clock = Simulated::new(0, 1);
        let mut feed = Scripted::new(items, &clock);
        let timing = Timing {
            delay_ns: 2 * MS,
            lead_ns: 0,
            pulse_ns: 100 * US,
            window_ns: 100 * US,
            setup_ns: 50 * US,
        };
        let mut sched = Scheduler::new(timing, Mode::Purity, 64, 64);
        let mut outputs = Outputs::new();
        let sink = SerialSink::open(&p.path, 115_200, format).unwrap();
        outputs.add(format!("serial {}", p.path), Box::new(sink), 64);
        let st = run(
            &mut feed,
            &mut sched,
            &clock,
            Waiting {
                setting: WaitSetting::Sleep,
                spin_ns: 0,
                poll_ns: 100 * US,
            },
            outputs,
            &RunOptions {
                count: Some(6),
                idle_timeout: None,
                keep_outcomes: false,
            },
            &|| false,
        )
        .unwrap();
        assert_eq!((st.counts.fired, st.counts.not_target), (5, 1));
        assert!(st.counts.balanced());
        assert_eq!(st.outputs[0].written, 5);
        // Five records, in fire (= acquisition) order, each complete.
        let (indices, targets): (Vec<u64>, Vec<u64>) = match format {
            SerialFormat::Text => {
                // Each line is "P 1 <i> <target> <fired>\n": read line by line.
                let mut all = String::new();
                let mut f = p.master.try_clone().unwrap();
                let deadline = Instant::now() + Duration::from_secs(10);
                while all.matches('\n').count() < 5 {
                    assert!(Instant::now() < deadline, "got only {all:?}");
                    let mut b = [0u8; 256];
                    let n = f.read(&mut b).unwrap();
                    all.push_str(std::str::from_utf8(&b[..n]).unwrap());
                }
                all.lines()
                    .map(|l| {
                        let w: Vec<&str> = l.split(' ').collect();
                        assert_eq!((w.len(), w[0], w[1]), (5, "P", "1"), "{l:?}");
                        let fired: u64 = w[4].parse().unwrap();
                        let target: u64 = w[3].parse().unwrap();
                        assert!(fired >= target);
                        (w[2].parse::<u64>().unwrap(), target)
                    })
                    .unzip()
            }
            SerialFormat::Binary => {
                let b = read_master(&p, 5 * 32, Duration::from_secs(10));
                b.chunks(32)
                    .map(|r| {
                        assert_eq!(&r[0..4], b"GVTP");
                        assert_eq!(u32::from_le_bytes(r[4..8].try_into().unwrap()), 1);
                        (
                            u64::from_le_bytes(r[8..16].try_into().unwrap()),
                            u64::from_le_bytes(r[16..24].try_into().unwrap()),
                        )
                    })
                    .unzip()
            }
        };
        assert_eq!(indices, [0, 1, 2, 3, 4], "{format:?}");
        let want: Vec<u64> = acq.iter().map(|a| a + timing.delay_ns).collect();
        assert_eq!(
            targets, want,
            "{format:?}: target = acquisition + delay − lead"
        );
    }
}

#[test]
fn a_serial_path_that_is_not_a_terminal_is_refused_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("not-a-tty");
    std::fs::write(&f, b"").unwrap();
    let e = SerialSink::open(f.to_str().unwrap(), 9600, SerialFormat::Text)
        .err()
        .expect("a plain file is not a serial port");
    assert!(
        e.to_string().contains("not-a-tty") && e.to_string().contains("not a terminal"),
        "{e}"
    );
    let e = SerialSink::open("/nonexistent/tty", 9600, SerialFormat::Text)
        .err()
        .unwrap();
    assert!(e.to_string().contains("/nonexistent/tty"), "{e}");
}

/// `guvsort gate` as a child, its stdout (the JSON summary) collected at exit.
fn spawn_gate(args: &[&str]) -> std::process::Child {
    Command::new(env!("CARGO_BIN_EXE_guvsort"))
        .arg("gate")
        .args(args)
        .env("IOX2_LOG_LEVEL", "Error")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn guvsort gate")
}

fn finish(child: std::process::Child) -> serde_json::Value {
    let out = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "gate failed ({}): {stdout}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_str(&stdout).unwrap_or_else(|e| panic!("{e}: {stdout}"))
}

fn u(v: &serde_json::Value, p: &str) -> u64 {
    v.pointer(p)
        .and_then(serde_json::Value::as_u64)
        .unwrap_or_else(|| panic!("{p} in {v}"))
}

/// The decisions the tests send: 40 events 1 ms apart, every 4th a SORT; event 20 is a
/// SORT with a non-target 10 µs after it (purity aborts it), so 9 pulses fire.
fn script(now: u64) -> Vec<SortDecision> {
    let mut v: Vec<SortDecision> = (0..40)
        .map(|i| decision(i, i % 4 == 0, now + i * MS))
        .collect();
    v.push(decision(40, false, now + 20 * MS + 10 * US));
    v
}

fn check_summary(g: &serde_json::Value, n: u64) {
    assert_eq!(u(g, "/decisions"), n);
    let o = |k: &str| u(g, &format!("/outcomes/{k}"));
    assert_eq!(
        o("read"),
        o("fired") + o("late") + o("aborted") + o("not_target") + o("dropped"),
        "{g}"
    );
    assert_eq!(
        (o("fired"), o("aborted"), o("late"), o("not_target")),
        (9, 1, 0, 31),
        "{g}"
    );
    assert_eq!(g["mode"], "purity");
}

#[cfg(feature = "iceoryx2")]
#[test]
fn gate_over_iceoryx2_fires_to_serial_and_triggers_and_accounts_for_every_decision() {
    use guvsort::transport::iceoryx2::{Sink, Subscription};
    use guvsort::transport::DecisionSink;
    let prefix = format!("guvsort-test/{}-gate-iox", std::process::id());
    let names = ServiceNames::new(&prefix, "gate1").unwrap();
    let p = pty();
    let mut triggers = Subscription::<GateTrigger>::new(&names).unwrap();
    let mut sink = Sink::new(&names).unwrap();
    let gate = spawn_gate(&[
        "--from",
        "iceoryx2",
        "--service-prefix",
        &prefix,
        "--instrument",
        "gate1",
        // A fifth of a second of transit: no decision is late even on a loaded machine.
        "--delay-us",
        "200000",
        "--pulse-us",
        "100",
        "--mode",
        "purity",
        "--serial",
        &p.path,
        "--serial-format",
        "binary",
        "--iceoryx2-triggers",
        // Up until 3 s after the last decision: iceoryx2 takes a publisher's samples
        // with it when its process ends, and the DAQ side reads them meanwhile.
        "--idle-timeout",
        "3",
        "--json",
        "--quiet",
    ]);
    let deadline = Instant::now() + Duration::from_secs(60);
    while sink.decision_subscribers() < 1 {
        assert!(Instant::now() < deadline, "the gate never subscribed");
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(200));
    let now = guvsort::wire::monotonic_ns();
    for d in script(now) {
        sink.send_decision(&d).unwrap();
    }
    // The DAQ-side subscriber gets the pulses as GateTriggers while the gate runs.
    let mut got = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(30);
    while got.len() < 9 && Instant::now() < deadline {
        triggers.poll(|t| got.push(*t)).unwrap();
        std::thread::sleep(Duration::from_millis(5));
    }
    let g = finish(gate);
    check_summary(&g, 41);
    // The serial port got the 9 pulses, in order, 200 ms after acquisition.
    let b = read_master(&p, 9 * 32, Duration::from_secs(10));
    let idx: Vec<u64> = b
        .chunks(32)
        .map(|r| u64::from_le_bytes(r[8..16].try_into().unwrap()))
        .collect();
    assert_eq!(idx, [0, 4, 8, 12, 16, 24, 28, 32, 36], "event 20 aborted");
    for r in b.chunks(32) {
        let i = u64::from_le_bytes(r[8..16].try_into().unwrap());
        let target = u64::from_le_bytes(r[16..24].try_into().unwrap());
        assert_eq!(target, now + i * MS + 200 * MS);
    }
    assert_eq!(got.iter().map(|t| t.event_index).collect::<Vec<_>>(), idx);
    assert!(got
        .iter()
        .all(|t| t.mode == 0 && t.pulse_ns == 100_000 && t.fired_ns >= t.target_ns));
    assert_eq!(u(&g, "/outputs/0/written"), 9);
    assert_eq!(u(&g, "/outputs/1/written"), 9);
}

#[cfg(feature = "zenoh")]
#[test]
fn gate_over_zenoh_publishes_triggers_that_the_python_mirror_decodes() {
    use guvsort::transport::zenoh::{Session, SessionConfig, Sink, SinkOptions, Subscription};
    use guvsort::transport::DecisionSink;
    let prefix = format!("guvsort-test/{}-gate-zenoh", std::process::id());
    let names = ServiceNames::new(&prefix, "gate2").unwrap();
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let gate = spawn_gate(&[
        "--from",
        "zenoh",
        "--listen",
        &endpoint,
        "--service-prefix",
        &prefix,
        "--instrument",
        "gate2",
        "--delay-us",
        "500000",
        "--mode",
        "purity",
        "--zenoh-triggers",
        "--count",
        "41",
        "--json",
        "--quiet",
    ]);
    let session = Session::open(
        &names,
        &SessionConfig {
            connect: vec![endpoint],
            ..SessionConfig::default()
        },
    )
    .unwrap();
    let mut triggers = Subscription::<GateTrigger>::new(&session, 1024).unwrap();
    let mut sink = Sink::new(
        &session,
        SinkOptions {
            block_when_congested: true,
        },
    )
    .unwrap();
    sink.wait_for_decision_subscribers(Duration::from_secs(60))
        .unwrap();
    // Declarations travel on the link in order; let the trigger subscriber be known.
    std::thread::sleep(Duration::from_millis(500));
    let now = guvsort::wire::monotonic_ns();
    for d in script(now) {
        sink.send_decision(&d).unwrap();
    }
    let g = finish(gate);
    check_summary(&g, 41);
    let mut got = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(10);
    while got.len() < 9 && Instant::now() < deadline {
        triggers
            .wait(Duration::from_millis(50), |t| got.push(*t))
            .unwrap();
    }
    let idx: Vec<u64> = got.iter().map(|t| t.event_index).collect();
    assert_eq!(idx, [0, 4, 8, 12, 16, 24, 28, 32, 36]);
    for t in &got {
        assert_eq!(t.target_ns, now + t.event_index * MS + 500 * MS);
        assert_eq!(t.acq_timestamp_ns, now + t.event_index * MS);
    }

    // The Python mirror decodes the bytes as they travelled.
    use guvsort_proto::Wire;
    let Some(python) = std::env::var_os("GUVSORT_PYTHON") else {
        println!("SKIPPED (Python part): GUVSORT_PYTHON not set");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("trigger.bin");
    std::fs::write(&f, got[2].as_bytes()).unwrap();
    let client = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("clients/python");
    let out = Command::new(python)
        .args([
            "-c",
            "import sys, json; from guvsort_client.wire import decode_gate_trigger, trigger_to_dict; \
             print(json.dumps(trigger_to_dict(decode_gate_trigger(open(sys.argv[1], 'rb').read()))))",
        ])
        .arg(&f)
        .env("PYTHONPATH", &client)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let py: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let t = &got[2];
    assert_eq!(py["event_index"], t.event_index);
    assert_eq!(py["measurement_id"], t.measurement_id);
    assert_eq!(py["target_ns"], t.target_ns);
    assert_eq!(py["fired_ns"], t.fired_ns);
    assert_eq!(py["class"], i64::from(t.class));
    assert_eq!(py["mode"], "purity");
    assert_eq!(py["jitter_ns"], t.fired_ns - t.target_ns);
}

#[test]
fn a_gate_without_its_delay_is_refused_naming_the_key_and_print_config_lists_every_key() {
    let out = crate::cmd::guvsort(&["gate", "--from", "iceoryx2", "--count", "1"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{err}");
    assert!(
        err.contains("gate.delay_us") && err.contains("--distance-um"),
        "{err}"
    );
    let out = crate::cmd::guvsort(&[
        "gate",
        "--from",
        "iceoryx2",
        "--delay-us",
        "100",
        "--lead-us",
        "200",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{err}");
    assert!(err.contains("gate.lead_us"), "{err}");
    let out = crate::cmd::guvsort(&["gate", "--print-config"]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for d in guvsort::gate::config::GATE_KEYS {
        let name = d.key.rsplit_once('.').map_or(d.key, |(_, n)| n);
        assert!(
            text.contains(&format!("{name} =")),
            "{} missing:\n{text}",
            d.key
        );
    }
    // With a delay it is a config the gate takes.
    let g = guvsort::gate::GateConfig::from_toml(
        &text.replace("# delay_us = 2000.0", "delay_us = 2000.0"),
        "printed",
    )
    .unwrap();
    assert_eq!(g.gate.delay().unwrap().0, 2000.0);
}
