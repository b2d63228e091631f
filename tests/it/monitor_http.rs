//! `guvsort monitor --http` end to end over zenoh: the binary, listening on a loopback
//! zenoh endpoint, subscribes to `<prefix>/*/population`, `…/decisions` and
//! `…/measurements` of two sorters (instruments `mon-a` and `mon-b`, `serve` in this
//! process with zenoh input, decisions and reports), each fed by `client::replay` of a
//! simulated mixed scene over zenoh. The monitor's `/api/snapshot` then holds both
//! instruments (the wildcard key expression, told apart by key), each with the final
//! report's event count as its sorter counted it, three classes, down-sampled events,
//! and fit lines whose slope gives back the class's running K through the collective
//! law at the scene's viscosity, flow rate and channel width (computed here from the
//! simulation's metadata, independently of the monitor).
#![cfg(all(feature = "zenoh", feature = "dashboard", unix))]

use guvsort::client::{self, Client, ClientTransport, Rate, ReplayOptions};
use guvsort::measurement::{Measurement, Overrides};
use guvsort::mixture::Components;
use guvsort::physics::CollectiveLaw;
use guvsort::service::config::{SorterConfig, TransportKind};
use guvsort::service::serve::{self, ServeOptions};
use guvsort::simulate::{simulate, Scene};
use guvsort::transport::ServiceNames;
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn http_get(url: &str) -> String {
    use std::io::{Read, Write};
    let rest = url.strip_prefix("http://").unwrap();
    let (host, path) = rest.split_at(rest.find('/').unwrap());
    let mut s = std::net::TcpStream::connect(host).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    write!(
        s,
        "GET {path} HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n\r\n"
    )
    .unwrap();
    let mut out = String::new();
    s.read_to_string(&mut out).unwrap();
    out
}

struct Kill(std::process::Child);
impl Drop for Kill {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[test]
fn monitor_http_shows_every_instrument_of_the_prefix() {
    let prefix = format!("guvsort-test/{}-monitor_http", std::process::id());
    let monitor_ep = format!("tcp/127.0.0.1:{}", free_port());
    let mut child = Kill(
        Command::new(env!("CARGO_BIN_EXE_guvsort"))
            .args([
                "monitor",
                "--http",
                "127.0.0.1:0",
                "--events-every",
                "2",
                "--service-prefix",
                &prefix,
                "--listen",
                &monitor_ep,
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    // The monitor says where the page is (port 0: any free one).
    let mut err = BufReader::new(child.0.stderr.take().unwrap());
    let mut line = String::new();
    err.read_line(&mut line).unwrap();
    let at = line
        .find("http://")
        .unwrap_or_else(|| panic!("no address in {line:?}"));
    let base = line[at..].split_whitespace().next().unwrap().to_string();
    std::thread::spawn(move || for _ in err.lines() {});

    let sim = simulate(Scene::Mixed, 500, 4);
    let contours: Vec<_> = sim.events.iter().map(|e| e.contour.clone()).collect();
    let mut runs = Vec::new();
    for id in ["mon-a", "mon-b"] {
        let ep = format!("tcp/127.0.0.1:{}", free_port());
        let mut cfg = SorterConfig {
            instrument: id.into(),
            ..SorterConfig::default()
        };
        cfg.transport.service_prefix = prefix.clone();
        cfg.transport.input = TransportKind::Zenoh;
        cfg.transport.decisions = vec![TransportKind::Zenoh];
        cfg.transport.reports = vec![TransportKind::Zenoh];
        cfg.zenoh.listen = vec![ep.clone()];
        cfg.zenoh.connect = vec![monitor_ep.clone()];
        cfg.zenoh.block_when_congested = true;
        cfg.mixture.components = Components::Fixed(3);
        cfg.warmup.events = 200;
        cfg.warmup.background = false;
        cfg.refit.enabled = false;
        cfg.policy.deadline_us = 0;
        cfg.population.report_interval_ms = 200;
        let n = contours.len() as u64;
        let server = std::thread::spawn(move || {
            serve::serve(
                &cfg,
                ServeOptions {
                    max_events: Some(n),
                    ..ServeOptions::default()
                },
            )
        });
        let (prefix, contours, meta, monitor_ep) = (
            prefix.clone(),
            contours.clone(),
            sim.meta.clone(),
            monitor_ep.clone(),
        );
        let replayer = std::thread::spawn(move || {
            let c = Client::open(
                ClientTransport::Zenoh {
                    listen: vec![],
                    connect: vec![ep, monitor_ep],
                    security: Default::default(),
                    mode: Default::default(),
                },
                ServiceNames::new(&prefix, id).unwrap(),
            )
            .unwrap();
            let mut feeder = c.feeder(true).unwrap();
            let mut decisions = c.decisions().unwrap();
            feeder.wait_for_sorter(Duration::from_secs(60)).unwrap();
            let info = client::measurement_info(1, &meta, id);
            client::replay(
                &contours,
                &info,
                &mut feeder,
                &mut decisions,
                &ReplayOptions {
                    rate: Rate::Max { window: 16 },
                    loops: 1,
                    measurement_id: 1,
                    drain_timeout: Duration::from_secs(30),
                },
            )
            .unwrap()
        });
        runs.push((id, server, replayer));
    }
    let mut events_in = Vec::new();
    for (id, server, replayer) in runs {
        let st = replayer.join().unwrap();
        assert_eq!(st.missing, 0, "{id}: every event decided");
        let s = server.join().unwrap().unwrap();
        events_in.push((id, s.counters.events_in));
    }

    // Independent: ln_scale of the scene from its metadata.
    let meas = Measurement::resolve(&sim.meta, &Overrides::default()).unwrap();
    let (l, ln_scale) = (meas.channel_width_um, meas.ln_scale());
    let law = CollectiveLaw::default();
    let t0 = Instant::now();
    let snap = loop {
        let body = http_get(&format!("{base}api/snapshot"));
        let json = body.split_once("\r\n\r\n").map(|(_, b)| b).unwrap_or("");
        let v: serde_json::Value = serde_json::from_str(json).unwrap_or_default();
        let done = events_in
            .iter()
            .all(|(id, n)| v["instruments"][id]["report"]["events_in"].as_u64() == Some(*n));
        if done {
            break v;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "the monitor's page did not get both final reports: {json:.600}"
        );
        std::thread::sleep(Duration::from_millis(100));
    };
    for (id, _) in &events_in {
        let p = &snap["instruments"][id];
        let rep = &p["report"];
        assert_eq!(
            rep["classes"].as_array().unwrap().len(),
            3,
            "{id}: three classes"
        );
        assert!(
            p["events"].as_array().unwrap().len() > 50,
            "{id}: down-sampled events reached the page"
        );
        assert_eq!(
            rep["channel_width_um"].as_f64(),
            Some(l),
            "{id}: L from the measurement"
        );
        let mut lines = 0;
        for c in rep["classes"].as_array().unwrap() {
            let (Some(s), Some(k)) = (c["fit_slope_per_um2"].as_f64(), c["k_running"].as_f64())
            else {
                continue;
            };
            lines += 1;
            let back = law.ln_k(s, l, ln_scale).unwrap().exp();
            assert!(
                (back / k - 1.0).abs() < 1e-9,
                "{id}: the line's slope gives K {back}, the report says {k}"
            );
            assert!(c["fit_intercept"].as_f64().is_some_and(f64::is_finite));
        }
        assert!(
            lines >= 2,
            "{id}: fit lines for the vesicle classes ({lines})"
        );
    }
    // SIGTERM: the monitor stops its page and exits 0.
    unsafe { libc::kill(child.0.id() as i32, libc::SIGTERM) };
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = child.0.try_wait().unwrap() {
            break s;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "monitor did not exit on SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(status.success(), "{status:?}");
}
