//! `serve --state`: killed and restarted, the service resumes from its persisted state
//! without a new warm-up (over iceoryx2, the `guvsort` binary as a child process, a
//! private service prefix).
//!
//! `serve_resumes_after_sigkill`: a simulated `mixed` measurement (2000 events, DOPC +
//! SM/Chol + outliers). Serve A gets events 0..800 (warm-up of 500, then online); once
//! its state file shows all 800 (persist interval 0.2 s; a bounded wait, no blind
//! sleep) it is SIGKILLed. Serve B starts with the same `--state`, says it resumed, and
//! gets events 800..2000 as a second measurement (id 2: the per-measurement duplicate
//! check is not persisted, a new measurement is what a restarted acquisition sends);
//! it is stopped with SIGTERM. Compared with:
//! - a run without restart (in-process `serve`, all 2000 events): B's decisions of
//!   events 800.. are the same (class, verdict, reason, posterior, ln K, bit for bit)
//!   and its running K per class is the same;
//! - the batch analysis (`analyze`) of the same 2000 events: B's running K of every
//!   vesicle class within 5 %.
//!
//! `serve_refuses_a_corrupt_state`: a torn file, a NaN, a state of another component
//! count: exit code 3 and a message naming the file (and the field), the file left as
//! it was.
#![cfg(all(feature = "iceoryx2", unix))]

use crate::common::live::{self, Via, INSTRUMENT};
use guvsort::client::{self, Client, ClientTransport, Rate, ReplayOptions, ReplayStats};
use guvsort::service::config::SorterConfig;
use guvsort::service::serve::{self, ServeOptions};
use guvsort::service::state::SorterState;
use guvsort::simulate::{simulate, Scene, SimMeasurement};
use guvsort::transport::ServiceNames;
use guvsort_proto::{class_flags, decision_flags, ReasonCode, SortDecision};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const EXE: &str = env!("CARGO_BIN_EXE_guvsort");

fn replay(
    cfg: &SorterConfig,
    sim: &SimMeasurement,
    range: std::ops::Range<usize>,
    measurement_id: u32,
) -> ReplayStats {
    let contours: Vec<_> = sim.events[range]
        .iter()
        .map(|e| e.contour.clone())
        .collect();
    let names = ServiceNames::new(&cfg.transport.service_prefix, &cfg.instrument).unwrap();
    let c = Client::open(ClientTransport::Iceoryx2, names).unwrap();
    let mut feeder = c.feeder(true).unwrap();
    let mut decisions = c.decisions().unwrap();
    feeder
        .wait_for_sorter(live::TIMEOUT)
        .expect("the sorter subscribed");
    let info = client::measurement_info(measurement_id, &sim.meta, INSTRUMENT);
    let st = client::replay(
        &contours,
        &info,
        &mut feeder,
        &mut decisions,
        &ReplayOptions {
            rate: Rate::Max {
                window: live::WINDOW,
            },
            loops: 1,
            measurement_id,
            drain_timeout: live::TIMEOUT,
        },
    )
    .unwrap();
    assert_eq!(
        (st.sent, st.missing, st.duplicates, st.unexpected),
        (contours.len() as u64, 0, 0, 0),
        "every event got exactly one decision"
    );
    st
}

fn decisions(st: &ReplayStats) -> Vec<SortDecision> {
    st.per_event
        .iter()
        .map(|d| d.expect("no decision missing"))
        .collect()
}

fn spawn_serve(scene: &Path, state: &Path, stderr: &Path) -> Child {
    Command::new(EXE)
        .args(["serve", "--json", "--config"])
        .arg(scene)
        .arg("--state")
        .arg(state)
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(stderr).unwrap())
        .spawn()
        .unwrap()
}

/// Bounded wait until the state file holds `events_in` events.
fn wait_for_state(path: &Path, events_in: u64, child: &mut Child) -> SorterState {
    let t0 = Instant::now();
    loop {
        // A read can only see a whole file (written atomically); before the first
        // persist there is none.
        if let Ok(text) = std::fs::read_to_string(path) {
            let st =
                SorterState::from_json(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            if st.counters.events_in == events_in {
                return st;
            }
        }
        assert!(
            t0.elapsed() < live::TIMEOUT,
            "no state with {events_in} events at {}",
            path.display()
        );
        assert!(child.try_wait().unwrap().is_none(), "serve exited early");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn bits(d: &SortDecision) -> (u8, u16, i8, u32, u64, u32) {
    (
        d.verdict,
        d.reason,
        d.class,
        d.posterior.to_bits(),
        d.ln_k.to_bits(),
        d.flags,
    )
}

#[test]
fn serve_resumes_after_sigkill() {
    let (n, n1) = (2000usize, 800usize);
    let sim = simulate(Scene::Mixed, n, 1);
    let dir = tempfile::tempdir().unwrap();
    let state = dir.path().join("e2e.state.json");
    let mut cfg = live::config("serve_resumes_after_sigkill", &Via::Iceoryx2, 3);
    cfg.state.interval_s = 0.2;
    let scene = dir.path().join("scene.toml");
    std::fs::write(&scene, toml::to_string(&cfg).unwrap()).unwrap();

    // Serve A: events 0..800, then SIGKILL once they are persisted.
    let mut a = spawn_serve(&scene, &state, &dir.path().join("a.err"));
    let ra = decisions(&replay(&cfg, &sim, 0..n1, 1));
    assert!(
        ra.iter()
            .filter(|d| d.reason == ReasonCode::WARMUP.code())
            .count()
            >= 400,
        "serve A warmed up"
    );
    let persisted = wait_for_state(&state, n1 as u64, &mut a);
    a.kill().unwrap(); // SIGKILL
    assert!(!a.wait().unwrap().success(), "killed, not finished");
    let c = &persisted.counters;
    let decided: u64 = c.decisions.values().sum::<u64>();
    let dropped: u64 = c.drops.values().sum::<u64>();
    println!(
        "serve A: persisted {} events in = {decided} decisions + {dropped} drops; {}",
        c.events_in,
        persisted.summary()
    );
    assert_eq!(
        (c.events_in, decided, dropped),
        (n1 as u64, n1 as u64, 0),
        "serve A: events_in == decisions + drops"
    );
    let a_err = std::fs::read_to_string(dir.path().join("a.err")).unwrap();
    assert!(
        a_err.contains("no state at"),
        "serve A started afresh: {a_err}"
    );

    // Serve B: same --state, events 800..2000 as measurement 2, then SIGTERM.
    let b = spawn_serve(&scene, &state, &dir.path().join("b.err"));
    let rb = decisions(&replay(&cfg, &sim, n1..n, 2));
    // SAFETY: kill(2) on our own child's pid.
    assert_eq!(
        unsafe { libc::kill(b.id() as libc::pid_t, libc::SIGTERM) },
        0
    );
    let out = b.wait_with_output().unwrap();
    let b_err = std::fs::read_to_string(dir.path().join("b.err")).unwrap();
    assert!(out.status.success(), "serve B: {:?}\n{b_err}", out.status);
    println!("serve B stderr: {}", b_err.trim());
    assert!(
        b_err.contains(&format!("resumed from {}", state.display()))
            && b_err.contains(&format!("{} events learned", persisted.events_learned())),
        "{b_err}"
    );
    let sb: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(sb["resumed"]["events_in"].as_u64(), Some(n1 as u64), "{sb}");
    assert_eq!(sb["resumed"]["warmed_up"].as_bool(), Some(true));
    let (ein, dec, drops) = (
        sb["events_in"].as_u64().unwrap(),
        sb["decisions"].as_u64().unwrap(),
        sb["drops"].as_u64().unwrap(),
    );
    println!(
        "serve B: cumulative events_in {ein} = {dec} decisions + {drops} drops; {} state writes",
        sb["state_writes"]
    );
    assert_eq!(ein, dec + drops, "serve B: events_in == decisions + drops");
    assert_eq!(
        (ein, drops),
        (n as u64, 0),
        "the counters continue from the state"
    );
    assert!(sb["state_writes"].as_u64().unwrap() >= 1);
    // No warm-up after the restart: the first vesicle event is decided by the model.
    assert!(rb.iter().all(|d| d.reason != ReasonCode::WARMUP.code()
        && d.reason != ReasonCode::UNKNOWN_MEASUREMENT.code()));
    let first = rb
        .iter()
        .position(|d| {
            d.flags & decision_flags::HAS_LN_K != 0
                && d.verdict != guvsort_proto::Verdict::Reject.code()
        })
        .expect("a vesicle event");
    let d = rb[first];
    println!("serve B: first vesicle event (index {first} after the restart): reason {}, class {}, posterior {:.4}", ReasonCode::from_u16(d.reason).unwrap(), d.class, d.posterior);
    assert!(
        d.flags & decision_flags::HAS_POSTERIOR != 0 && d.class >= 0,
        "decided by the online model: {d:?}"
    );
    // The state written at shutdown has every event.
    let last = SorterState::from_json(&std::fs::read_to_string(&state).unwrap()).unwrap();
    assert_eq!(last.counters.events_in, n as u64);

    // Without a restart: in-process serve, all events in one measurement.
    let mut cfg_ref = live::config("serve_resumes_after_sigkill-ref", &Via::Iceoryx2, 3);
    cfg_ref.state.path = None;
    let serve_cfg = cfg_ref.clone();
    let server = std::thread::spawn(move || {
        serve::serve(
            &serve_cfg,
            ServeOptions {
                max_events: Some(n as u64),
                ..ServeOptions::default()
            },
        )
    });
    let rr = decisions(&replay(&cfg_ref, &sim, 0..n, 1));
    let sr = server.join().unwrap().unwrap();
    assert_eq!(
        sr.counters.events_in,
        sr.counters.decided() + sr.counters.dropped(),
        "reference: events_in == decisions + drops"
    );
    assert_eq!(sr.counters.dropped(), 0);
    for (i, (x, y)) in rr[..n1].iter().zip(&ra).enumerate() {
        assert_eq!(bits(x), bits(y), "event {i}: serve A and the reference run");
    }
    for (i, (x, y)) in rr[n1..].iter().zip(&rb).enumerate() {
        assert_eq!(
            bits(x),
            bits(y),
            "event {}: the restarted serve and the run without restart",
            n1 + i
        );
    }

    // Running K after the restart vs the run without restart and the batch analysis.
    let batch = live::batch(&sim, 3);
    let classes = sb["classes"].as_array().unwrap();
    let ref_classes = sr.final_report.classes();
    assert_eq!(
        (classes.len(), ref_classes.len(), batch.populations.len()),
        (3, 3, 3)
    );
    let mut vesicles = 0;
    for (i, p) in batch.populations.iter().enumerate() {
        let kb_run = classes[i]["k_running"].as_f64();
        let kr = (ref_classes[i].flags & class_flags::NO_K_RUNNING == 0)
            .then_some(ref_classes[i].k_running);
        println!("class {i} ({:?}): running K after restart {kb_run:?}, without restart {kr:?}, batch collective {:?} N/m", p.role, p.k_collective);
        assert_eq!(
            kb_run.is_some(),
            kr.is_some(),
            "class {i}: running K after the restart iff without"
        );
        if let (Some(x), Some(y)) = (kb_run, kr) {
            assert!(
                (x - y).abs() <= 1e-9 * y.abs(),
                "class {i}: {x} after the restart, {y} without"
            );
        }
        if p.role != guvsort::analysis::Role::Vesicle {
            continue;
        }
        vesicles += 1;
        let (kl, kb) = (
            kb_run.expect("a vesicle class has a running K"),
            p.k_collective.expect("batch K"),
        );
        println!(
            "class {i}: running K after restart {kl:.4} N/m vs batch {kb:.4} N/m: {:+.2} %",
            100.0 * (kl - kb) / kb
        );
        assert!((kl - kb).abs() / kb < 0.05, "class {i}: {kl} vs batch {kb}");
    }
    assert_eq!(vesicles, 2, "DOPC and SM/Chol");
}

#[test]
fn serve_refuses_a_corrupt_state() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = live::config("serve_refuses_a_corrupt_state", &Via::Iceoryx2, 3);
    cfg.transport.idle_timeout_ms = 1;
    let scene = dir.path().join("scene.toml");
    std::fs::write(&scene, toml::to_string(&cfg).unwrap()).unwrap();
    // A valid 2-component state (from a sorter fed in-process), then damaged copies.
    let sim = simulate(Scene::Mixed, 300, 4);
    let mut c2 = cfg.clone();
    c2.mixture.components = guvsort::mixture::Components::Fixed(2);
    c2.warmup.events = 100;
    let mut s = guvsort::service::Sorter::new(c2, None).unwrap();
    s.on_measurement(
        &client::measurement_info(1, &sim.meta, INSTRUMENT),
        &Default::default(),
    )
    .unwrap();
    let mut ev = Box::new(guvsort_proto::ContourEvent::new(1, 0, 0, 0));
    for (i, e) in sim.events.iter().enumerate() {
        client::fill_event(&mut ev, &e.contour);
        ev.event_index = i as u64;
        let (_, l) = s.decide(&ev, 1);
        s.learn(l).unwrap();
    }
    assert!(s.warmed_up());
    let json = s.snapshot().to_json().unwrap();
    let mean = serde_json::to_string(&s.snapshot().mixture.unwrap().components[1].mean).unwrap();
    for (name, text, want) in [
        ("torn", json[..json.len() / 3].to_string(), "not valid JSON"),
        (
            "nan",
            json.replacen(&format!("\"mean\": {mean}"), "\"mean\": NaN", 1),
            "mixture.components[1].mean",
        ),
        (
            "two-components",
            json.clone(),
            "mixture.components: 2 components in the state, mixture.components = { fixed = 3 }",
        ),
    ] {
        let path = dir.path().join(format!("{name}.json"));
        std::fs::write(&path, &text).unwrap();
        let o = Command::new(EXE)
            .args(["serve", "--config"])
            .arg(&scene)
            .arg("--state")
            .arg(&path)
            .stdout(Stdio::null())
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        println!("{name}: exit {:?}: {}", o.status.code(), err.trim());
        assert_eq!(o.status.code(), Some(3), "{name}: bad input");
        assert!(
            err.contains(&path.display().to_string()) && err.contains(want),
            "{name}: {err}"
        );
        assert_eq!(
            std::fs::read_to_string(&path).unwrap(),
            text,
            "{name}: the file is left as it was"
        );
    }
}
