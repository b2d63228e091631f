//! `guvsort replay --to zenoh` against a `guvsort serve` with the production zenoh
//! settings (decisions `CongestionControl::Drop`), five times in a row: every event gets
//! its decision every time (issue 11: one run had reported "18 events got no decision"
//! while serve counted all 2000 sent — express decisions dropped by a stalled zenoh TX
//! queue; `transport::zenoh::tests::a_burst_of_decisions_through_the_dropping_sink_loses_none`
//! shows the mechanism). Replays are paced at 4000 events/s as in that report, each under
//! its own measurement id, into one serve process.
#![cfg(feature = "zenoh")]

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const RUNS: u32 = 5;
const N: usize = 2000;

#[test]
fn zenoh_replays_into_a_dropping_sorter_miss_no_decision() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("mixed.rtdc");
    let sim = guvsort::simulate::simulate(guvsort::simulate::Scene::Mixed, N, 3);
    guvsort::simulate::write(&sim, &file).unwrap();
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let ep = format!("tcp/127.0.0.1:{port}");
    let prefix = format!("guvsort-test/{}-zreplay", std::process::id());
    // No deadline and no mixture (a fixed K gate): the run is about the transport. With
    // a warm-up, a debug sorter on a loaded machine blocked in the EM fit long enough for
    // a paced replay to overflow its zenoh input queue (counted QUEUE_FULL drops, not
    // the silent loss this test is about).
    let cfg = format!(
        "instrument = \"zrep\"\n[transport]\ninput = \"zenoh\"\ndecisions = [\"zenoh\"]\nreports = []\nservice_prefix = \"{prefix}\"\nidle_timeout_ms = 60000\n[zenoh]\nlisten = [\"{ep}\"]\n[stages]\nmixture = false\n[policy]\ntarget = {{ k_min = 1.0, k_max = 5.0 }}\ndeadline_us = 0\n"
    );
    let cfg_path = dir.path().join("scene.toml");
    std::fs::write(&cfg_path, cfg).unwrap();
    let total = u64::from(RUNS) * N as u64;
    let mut serve = Command::new(env!("CARGO_BIN_EXE_guvsort"))
        .args([
            "serve",
            "--config",
            cfg_path.to_str().unwrap(),
            "--max-events",
            &total.to_string(),
            "--json",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let mut missing = Vec::new();
    for run in 0..RUNS {
        let out = Command::new(env!("CARGO_BIN_EXE_guvsort"))
            .args([
                "replay",
                file.to_str().unwrap(),
                "--to",
                "zenoh",
                "--rate",
                "4000",
                "--json",
                "--timeout",
                "30",
            ])
            .args([
                "--connect",
                &ep,
                "--instrument",
                "zrep",
                "--service-prefix",
                &prefix,
                "--measurement-id",
                &(run + 1).to_string(),
            ])
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&out.stdout);
        let v: serde_json::Value = serde_json::from_str(&text).unwrap_or_else(|e| {
            panic!(
                "run {run}: replay JSON {e}: {text} {}",
                String::from_utf8_lossy(&out.stderr)
            )
        });
        println!("run {run}: sent {} decisions {} missing {} (first {}) duplicates {} rate {:.0}/s, status {}", v["sent"], v["decisions"], v["missing"], v["first_missing"], v["duplicates"], v["rate_hz"].as_f64().unwrap_or(0.0), v["measurement_status"]["state"]);
        assert_eq!(v["sent"], N as u64, "run {run}");
        assert_eq!(v["measurement_status"]["state"], "ACCEPTED", "run {run}");
        missing.push((
            v["missing"].as_u64().unwrap(),
            v["duplicates"].as_u64().unwrap(),
            out.status.code(),
        ));
    }
    let deadline = Instant::now() + Duration::from_secs(60);
    while serve.try_wait().unwrap().is_none() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(20));
    }
    if serve.try_wait().unwrap().is_none() {
        let _ = serve.kill();
    }
    let s: serde_json::Value =
        serde_json::from_slice(&serve.wait_with_output().unwrap().stdout).unwrap();
    println!(
        "serve: events_in {} decisions {} drops {} by reason {}",
        s["events_in"], s["decisions"], s["drops"], s["decisions_by_reason"]
    );
    assert_eq!(
        missing,
        vec![(0, 0, Some(0)); RUNS as usize],
        "(missing, duplicates, replay exit code) per run"
    );
    assert_eq!(s["events_in"], total);
    assert_eq!(s["drops"], 0, "{s}");
}
