//! Python acquisition → the real `guvsort serve` binary → Python subscriber (issue 7).
//!
//! A simulated `mixed` measurement is written (Zstd, as `guvsort simulate` does) into a
//! temp dir with a scene config. Three runs, each with a fresh `guvsort serve
//! --config … --max-events N --json` process and its own service prefix / port:
//!
//! 1. the reference: the Rust client (`guvsort::client::replay`, what `guvsort replay`
//!    runs) over iceoryx2;
//! 2. `python -m guvsort_client.replay` over iceoryx2;
//! 3. the same over zenoh (the sorter listens on a free loopback port, Python connects).
//!
//! In each, every event gets exactly one decision and serve counts `events_in ==
//! decisions + drops` with no drops; the Python runs' decisions (event_index → verdict,
//! reason, class) equal the reference's. `warmup.background = false` and no deadline
//! make the decisions a function of the input alone; both replayers use flow control (at
//! most 32 events in flight) so a slow debug sorter loses nothing.
//!
//! Needs `GUVSORT_PYTHON`: an interpreter with `iceoryx2==0.10.0 eclipse-zenoh==1.10.2
//! h5py numpy hdf5plugin` (hdf5plugin reads the Zstd datasets). Without it every test
//! prints `SKIPPED: GUVSORT_PYTHON not set` and passes.
#![cfg(all(feature = "iceoryx2", feature = "zenoh"))]

use guvsort::client::{self, Client, ClientTransport, Rate, ReplayOptions};
use guvsort::transport::ServiceNames;
use guvsort_proto::{ReasonCode, Verdict};
use std::collections::BTreeMap;
use std::ffi::OsString;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const N: usize = 1000;
const INSTRUMENT: &str = "pye2e";
const TIMEOUT: Duration = Duration::from_secs(120);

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

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// event_index → (verdict, reason, class) as names, the way Python prints them.
type Decisions = BTreeMap<u64, (String, String, Option<i64>)>;

enum Via<'a> {
    Iceoryx2,
    Zenoh(&'a str),
}

fn write_config(dir: &Path, name: &str, prefix: &str, via: &Via) -> PathBuf {
    let transport = match via {
        Via::Iceoryx2 => {
            "input = \"iceoryx2\"\ndecisions = [\"iceoryx2\"]\nwait = \"event\"".to_string()
        }
        Via::Zenoh(_) => "input = \"zenoh\"\ndecisions = [\"zenoh\"]".to_string(),
    };
    let zenoh = match via {
        Via::Zenoh(ep) => format!("[zenoh]\nlisten = [\"{ep}\"]\nblock_when_congested = true\n"),
        Via::Iceoryx2 => String::new(),
    };
    let text = format!(
        "instrument = \"{INSTRUMENT}\"\n\n[transport]\n{transport}\nreports = []\nservice_prefix = \"{prefix}\"\nidle_timeout_ms = 100000\n\n{zenoh}\n[warmup]\nevents = 300\nbackground = false\n\n[refit]\nenabled = false\n\n[mixture]\ncomponents = {{ fixed = 3 }}\n\n[policy]\ndeadline_us = 0\n"
    );
    let p = dir.join(format!("{name}.toml"));
    std::fs::write(&p, text).unwrap();
    p
}

/// A child process (killed if the test fails before it exits) whose stdout is read on
/// a thread as it comes (a JSON line larger than the pipe buffer must not block it).
struct Proc(Child, &'static str, Option<std::thread::JoinHandle<String>>);

impl Proc {
    fn new(mut c: Child, what: &'static str) -> Proc {
        let mut stdout = c.stdout.take().unwrap();
        let reader = std::thread::spawn(move || {
            let mut out = String::new();
            let _ = stdout.read_to_string(&mut out);
            out
        });
        Proc(c, what, Some(reader))
    }

    /// Waits (bounded) for exit; returns (exit code, stdout).
    fn finish(mut self) -> (i32, String) {
        let deadline = Instant::now() + TIMEOUT;
        loop {
            if let Some(st) = self.0.try_wait().unwrap() {
                let out = self.2.take().unwrap().join().unwrap();
                return (st.code().unwrap_or(-1), out);
            }
            assert!(
                Instant::now() < deadline,
                "{} did not exit within {TIMEOUT:?}",
                self.1
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if matches!(self.0.try_wait(), Ok(None)) {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

fn serve(config: &Path) -> Proc {
    let c = Command::new(env!("CARGO_BIN_EXE_guvsort"))
        .args([
            "serve",
            "--config",
            config.to_str().unwrap(),
            "--max-events",
            &N.to_string(),
            "--json",
        ])
        .env("IOX2_LOG_LEVEL", "Error")
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("start guvsort serve");
    Proc::new(c, "guvsort serve")
}

fn check_serve(p: Proc, what: &str) {
    let (code, out) = p.finish();
    assert_eq!(code, 0, "{what}: serve exit code; stdout {out}");
    let s: serde_json::Value =
        serde_json::from_str(&out).unwrap_or_else(|e| panic!("{what}: serve JSON {e}: {out}"));
    assert_eq!(s["events_in"], N as u64, "{what}: {s}");
    assert_eq!(
        s["events_in"].as_u64().unwrap(),
        s["decisions"].as_u64().unwrap() + s["drops"].as_u64().unwrap(),
        "{what}: {s}"
    );
    assert_eq!(s["drops"], 0, "{what}: {s}");
    assert_eq!(s["decisions_unsent"], 0, "{what}: {s}");
    println!("{what}: serve {}", s["decisions_by_reason"]);
}

fn setup() -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("mixed.rtdc");
    let sim = guvsort::simulate::simulate(guvsort::simulate::Scene::Mixed, N, 7);
    guvsort::simulate::write(&sim, &file).unwrap();
    (dir, file)
}

/// The reference: the Rust client replays the file into a serve binary over iceoryx2.
fn rust_reference(dir: &Path, file: &Path) -> Decisions {
    let p = prefix("py-e2e-rust-ref");
    let cfg = write_config(dir, "rust-ref", &p, &Via::Iceoryx2);
    let server = serve(&cfg);
    let (meta, contours) = client::load_contours(file).unwrap();
    let names = ServiceNames::new(&p, INSTRUMENT).unwrap();
    let c = Client::open(ClientTransport::Iceoryx2, names).unwrap();
    let mut decisions = c.decisions().unwrap();
    let mut feeder = c.feeder(true).unwrap();
    feeder
        .wait_for_sorter(TIMEOUT)
        .expect("serve subscribes to events");
    let info = client::measurement_info(1, &meta, INSTRUMENT);
    let st = client::replay(
        &contours,
        &info,
        &mut feeder,
        &mut decisions,
        &ReplayOptions {
            rate: Rate::Max { window: 32 },
            loops: 1,
            measurement_id: 1,
            drain_timeout: TIMEOUT,
        },
    )
    .unwrap();
    check_serve(server, "rust reference");
    assert_eq!(
        (st.sent, st.missing, st.duplicates, st.unexpected),
        (N as u64, 0, 0, 0)
    );
    // Python prints enum member names: Verdict's are `NoSort`/`Sort`/`Reject` (the Rust
    // variant names), ReasonCode's the upper-case names.
    let name = |v| Verdict::from_repr(v).map_or(format!("CODE_{v}"), |x| format!("{x:?}"));
    let reason = |r| ReasonCode::from_repr(r).map_or(format!("CODE_{r}"), |x| x.name().to_string());
    st.per_event
        .iter()
        .map(|d| {
            let d = d.expect("every event decided");
            (
                d.event_index,
                (
                    name(d.verdict),
                    reason(d.reason),
                    (d.class >= 0).then_some(d.class as i64),
                ),
            )
        })
        .collect()
}

fn python_run(py: &OsString, dir: &Path, file: &Path, test: &str, via: Via) -> Decisions {
    let p = prefix(test);
    let cfg = write_config(dir, test, &p, &via);
    let server = serve(&cfg);
    let client_dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("clients/python");
    let mut args: Vec<String> = vec![
        "-m".into(),
        "guvsort_client.replay".into(),
        file.to_str().unwrap().into(),
    ];
    match via {
        Via::Iceoryx2 => args.extend(["--to".into(), "iceoryx2".into()]),
        Via::Zenoh(ep) => {
            args.extend(["--to".into(), "zenoh".into(), "--connect".into(), ep.into()])
        }
    }
    args.extend(
        [
            "--prefix",
            &p,
            "--instrument",
            INSTRUMENT,
            "--rate",
            "0",
            "--window",
            "32",
            "--timeout",
            "60",
            "--json",
            "--per-event",
        ]
        .map(String::from),
    );
    let child = Command::new(py)
        .args(&args)
        .env("PYTHONPATH", &client_dir)
        .env("PYTHONDONTWRITEBYTECODE", "1")
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot start {py:?}: {e}"));
    let (code, out) = Proc::new(child, "python replay").finish();
    check_serve(server, test);
    assert_eq!(code, 0, "{test}: python replay exit code; stdout {out}");
    let s: serde_json::Value = serde_json::from_str(out.trim())
        .unwrap_or_else(|e| panic!("{test}: python JSON {e}: {out}"));
    assert_eq!(s["events_sent"], N as u64, "{test}");
    assert_eq!(s["decisions"], N as u64, "{test}");
    assert_eq!(s["n_missing"], 0, "{test}");
    assert_eq!(s["duplicates"], 0, "{test}");
    assert_eq!(
        s["refused_decisions"].as_array().unwrap().len(),
        0,
        "{test}"
    );
    s["per_event"]
        .as_array()
        .unwrap()
        .iter()
        .map(|d| {
            (
                d["event_index"].as_u64().unwrap(),
                (
                    d["verdict"].as_str().unwrap().to_string(),
                    d["reason"].as_str().unwrap().to_string(),
                    d["class"].as_i64(),
                ),
            )
        })
        .collect()
}

fn assert_same(a: &Decisions, b: &Decisions, what: &str) {
    assert_eq!(a.len(), N, "{what}: reference");
    assert_eq!(b.len(), N, "{what}");
    let diff: Vec<_> = a
        .iter()
        .filter(|(i, d)| b.get(i) != Some(d))
        .take(10)
        .map(|(i, d)| (i, d, b.get(i)))
        .collect();
    assert!(
        diff.is_empty(),
        "{what}: decisions differ from the Rust replay's (first 10: index, rust, python): {diff:?}"
    );
    let classified = a.values().filter(|d| d.2.is_some()).count();
    println!("{what}: all {N} decisions equal the Rust replay's ({classified} classified)");
}

#[test]
fn python_publisher_through_guvsort_serve_gets_the_rust_replays_decisions() {
    let Some(py) = python() else { return };
    let (dir, file) = setup();
    let reference = rust_reference(dir.path(), &file);
    let classified = reference
        .values()
        .filter(|d| d.2.is_some() && d.1 != "WARMUP")
        .count();
    assert!(
        classified > 500,
        "only {classified} events classified after warm-up"
    );
    let iox = python_run(&py, dir.path(), &file, "py-e2e-iox", Via::Iceoryx2);
    assert_same(&reference, &iox, "python over iceoryx2");
    let ep = format!("tcp/127.0.0.1:{}", free_port());
    let zen = python_run(&py, dir.path(), &file, "py-e2e-zenoh", Via::Zenoh(&ep));
    assert_same(&reference, &zen, "python over zenoh");
}
