//! A client built from `guvsort proto --layout --json` alone talks to a real
//! `guvsort serve`, over iceoryx2 and over zenoh (issue 11).
//!
//! `tests/layout_only_client.py` imports neither `clients/python` nor anything of the
//! Rust types: it packs every message with `struct` from the JSON's field list, takes
//! service names, iceoryx2 settings (including the event service it notifies), zenoh
//! publisher settings, enum values and sizes from the JSON, and sends trimmed events over
//! zenoh. It publishes a good measurement and N events, then a measurement with NaN
//! temperature and NaN viscosity and one event of it. This test checks, against what the
//! sorter must do by the documented contract (not against the client's own idea):
//! one decision per event, the first measurement ACCEPTED, the second REJECTED naming
//! `temperature_c` and the config key, and its event `UNKNOWN_MEASUREMENT`.
//!
//! Needs `GUVSORT_PYTHON` (a venv with iceoryx2 0.10 and eclipse-zenoh 1.10); without it
//! the tests print `SKIPPED: GUVSORT_PYTHON not set` and pass.
#![cfg(all(feature = "iceoryx2", feature = "zenoh"))]

use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const N: u64 = 40;

fn run(transport: &str) {
    let Some(py) = std::env::var_os("GUVSORT_PYTHON") else {
        println!("SKIPPED: GUVSORT_PYTHON not set");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let layout = dir.path().join("layout.json");
    let out = Command::new(env!("CARGO_BIN_EXE_guvsort"))
        .args(["proto", "--layout", "--json"])
        .output()
        .unwrap();
    assert!(out.status.success());
    std::fs::write(&layout, &out.stdout).unwrap();
    let prefix = format!("guvsort-test/{}-layout-{transport}", std::process::id());
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let ep = format!("tcp/127.0.0.1:{port}");
    let io = match transport {
        "zenoh" => format!("input = \"zenoh\"\ndecisions = [\"zenoh\"]\n[zenoh]\nlisten = [\"{ep}\"]\nblock_when_congested = true\n"),
        _ => "input = \"iceoryx2\"\ndecisions = [\"iceoryx2\"]\nwait = \"event\"\n".to_owned(),
    };
    let cfg = format!(
        "instrument = \"lay\"\n[transport]\nservice_prefix = \"{prefix}\"\nreports = []\nidle_timeout_ms = 60000\n{io}\n[stages]\nmixture = false\n[policy]\ntarget = {{ k_min = 0.01, k_max = 100.0 }}\ndeadline_us = 0\n"
    );
    let cfg_path = dir.path().join("scene.toml");
    std::fs::write(&cfg_path, cfg).unwrap();
    let mut serve = Command::new(env!("CARGO_BIN_EXE_guvsort"))
        .args([
            "serve",
            "--config",
            cfg_path.to_str().unwrap(),
            "--max-events",
            &(N + 1).to_string(),
            "--json",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/layout_only_client.py");
    let client = Command::new(&py)
        .arg(&script)
        .args([
            layout.to_str().unwrap(),
            transport,
            &prefix,
            "lay",
            &N.to_string(),
            &ep,
        ])
        // Nothing of the project is importable: the JSON is all the client has.
        .env_remove("PYTHONPATH")
        .current_dir(dir.path())
        .output()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(60);
    while serve.try_wait().unwrap().is_none() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(20));
    }
    if serve.try_wait().unwrap().is_none() {
        let _ = serve.kill();
    }
    let serve_out = serve.wait_with_output().unwrap();
    let text = String::from_utf8_lossy(&client.stdout);
    println!("{text}");
    assert!(
        client.status.success(),
        "client failed: {}",
        String::from_utf8_lossy(&client.stderr)
    );
    let statuses: Vec<&str> = text.lines().filter(|l| l.starts_with("STATUS ")).collect();
    assert_eq!(
        statuses.len(),
        2,
        "one status per MeasurementInfo: {statuses:?}"
    );
    assert!(
        statuses[0].starts_with("STATUS 1 ACCEPTED NONE accepted"),
        "{}",
        statuses[0]
    );
    assert!(
        statuses[1].starts_with("STATUS 2 REJECTED TEMPERATURE_C "),
        "{}",
        statuses[1]
    );
    assert!(
        statuses[1].contains("measurement.defaults.temperature_c"),
        "names the config key: {}",
        statuses[1]
    );
    let mut per_event: BTreeMap<(u64, u64), Vec<String>> = BTreeMap::new();
    for l in text.lines().filter(|l| l.starts_with("DECISION ")) {
        let w: Vec<&str> = l.split(' ').collect();
        per_event
            .entry((w[1].parse().unwrap(), w[2].parse().unwrap()))
            .or_default()
            .push(w[4].to_owned());
    }
    let mut want: Vec<(u64, u64)> = (0..N).map(|i| (1, 1000 + i)).collect();
    want.push((2, 0));
    assert_eq!(
        per_event.keys().copied().collect::<Vec<_>>(),
        want,
        "one decision per event, none extra"
    );
    assert!(
        per_event.values().all(|v| v.len() == 1),
        "exactly one decision each"
    );
    assert_eq!(per_event[&(2, 0)], vec!["UNKNOWN_MEASUREMENT".to_owned()]);
    for i in 0..N {
        let r = &per_event[&(1, 1000 + i)][0];
        assert!(
            !["UNKNOWN_MEASUREMENT", "REJECT_VERSION", "REJECT_CONTOUR"].contains(&r.as_str()),
            "event {i}: {r}"
        );
    }
    let s: serde_json::Value =
        serde_json::from_slice(&serve_out.stdout).unwrap_or_else(|e| panic!("serve JSON: {e}"));
    assert_eq!(s["events_in"], N + 1, "{s}");
}

#[test]
fn layout_only_client_over_iceoryx2() {
    run("iceoryx2");
}

#[test]
fn layout_only_client_over_zenoh() {
    run("zenoh");
}
