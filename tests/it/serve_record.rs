//! Recording wired into the live service, end to end over iceoryx2:
//!
//! - `serve_record_in_process`: `serve` with `[record] path` in a temp dir, fed by
//!   `client::replay` of a simulated mixed scene. The finished file opens with
//!   `RtdcFile`; it holds one row per decision the replayer received from the moment
//!   the sorter had the measurement (the recorder is created on the first accepted
//!   measurement, so decisions before it — `UNKNOWN_MEASUREMENT` — are not recorded),
//!   and its userdef class / verdict / reason / event-index columns and its contours
//!   equal the replayer's decisions and the replayed contours; the configuration and
//!   the final report are its logs; dclab's check accepts it (`GUVSORT_PYTHON`).
//! - `serve_record_survives_sigkill`: the `guvsort` binary `serve --record` as a child,
//!   SIGKILLed after the replayer got its decisions; `record::recover` then gives a
//!   readable file with every event of the segments flushed before the kill, each row
//!   equal to the decision the replayer got for it.
//! - `serve_recovers_leftover_segments_at_start`: leftover segments of an unfinished
//!   recording at the path are recovered by the next `serve` before it records
//!   (moved aside to `<stem>.recovered-1.rtdc`), and the new recording is complete.
//! - `analyze_export_round_trip`: `analyze --export` writes every event with the
//!   per-event results of an independent `analysis::analyze` of the same file, and the
//!   analysis JSON as its log; analysing the exported file again gives the same JSON
//!   populations.
#![cfg(all(feature = "iceoryx2", unix))]

use guvsort::analysis::{self, AnalysisConfig};
use guvsort::client::{self, Client, ClientTransport, Rate, ReplayOptions, ReplayStats};
use guvsort::io::RtdcFile;
use guvsort::measurement::{Measurement, Overrides};
use guvsort::mixture::Components;
use guvsort::record::{self, userdef};
use guvsort::service::config::{SorterConfig, TransportKind, WaitMode};
use guvsort::service::serve::{self, ServeOptions};
use guvsort::simulate::{simulate, Scene};
use guvsort::transport::ServiceNames;
use guvsort_proto::{ReasonCode, SortDecision};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const EXE: &str = env!("CARGO_BIN_EXE_guvsort");

fn prefix(test: &str) -> String {
    format!("guvsort-test/{}-{test}", std::process::id())
}

fn scene_config(prefix: &str, instrument: &str) -> SorterConfig {
    let mut cfg = SorterConfig {
        instrument: instrument.into(),
        ..SorterConfig::default()
    };
    cfg.transport.service_prefix = prefix.into();
    cfg.transport.input = TransportKind::Iceoryx2;
    cfg.transport.wait = WaitMode::Busy;
    cfg.transport.decisions = vec![TransportKind::Iceoryx2];
    cfg.mixture.components = Components::Fixed(3);
    cfg.warmup.events = 200;
    cfg.warmup.background = false;
    cfg.refit.enabled = false;
    cfg.policy.deadline_us = 0;
    cfg
}

fn replay(
    prefix: &str,
    instrument: &str,
    contours: &[Vec<guvsort::geometry::Point>],
    meta: &guvsort::measurement::RawMeta,
) -> ReplayStats {
    let names = ServiceNames::new(prefix, instrument).unwrap();
    let c = Client::open(ClientTransport::Iceoryx2, names).unwrap();
    let mut feeder = c.feeder(true).unwrap();
    let mut decisions = c.decisions().unwrap();
    feeder
        .wait_for_sorter(Duration::from_secs(60))
        .expect("the sorter subscribed");
    let info = client::measurement_info(1, meta, instrument);
    let st = client::replay(
        contours,
        &info,
        &mut feeder,
        &mut decisions,
        &ReplayOptions {
            rate: Rate::Max { window: 32 },
            loops: 1,
            measurement_id: 1,
            drain_timeout: Duration::from_secs(60),
        },
    )
    .unwrap();
    assert_eq!(
        (st.missing, st.duplicates, st.unexpected),
        (0, 0, 0),
        "every event got exactly one decision"
    );
    st
}

fn column(f: &RtdcFile, k: usize) -> Vec<f64> {
    f.feature(&format!("userdef{k}"))
        .unwrap()
        .unwrap_or_else(|| panic!("userdef{k} missing"))
}

/// The decisions from the first one the sorter made with the measurement known: what
/// the recorder (created on the first accepted measurement) sees. The ones before are
/// all `UNKNOWN_MEASUREMENT`.
fn recordable(st: &ReplayStats) -> Vec<SortDecision> {
    let all: Vec<SortDecision> = st
        .per_event
        .iter()
        .map(|d| d.expect("no decision missing"))
        .collect();
    let first = all
        .iter()
        .position(|d| d.reason != ReasonCode::UNKNOWN_MEASUREMENT.code())
        .expect("some decision with the measurement known");
    assert!(
        all[first..]
            .iter()
            .all(|d| d.reason != ReasonCode::UNKNOWN_MEASUREMENT.code()),
        "the measurement stays known once seen"
    );
    all[first..].to_vec()
}

/// Rows of `path` equal `want` (one per decision, in order): class, verdict, reason,
/// event index, ln K; and contours equal the replayed ones.
fn assert_rows_are(path: &Path, want: &[SortDecision], contours: &[Vec<guvsort::geometry::Point>]) {
    let mut f = RtdcFile::open(path).unwrap();
    assert_eq!(
        f.len(),
        want.len(),
        "{}: one row per decision",
        path.display()
    );
    let (class, verdict, reason, index, lnk) = (
        column(&f, userdef::CLASS),
        column(&f, userdef::VERDICT),
        column(&f, userdef::REASON),
        column(&f, userdef::EVENT_INDEX),
        column(&f, userdef::LN_K),
    );
    let mut c = Vec::new();
    for (row, d) in want.iter().enumerate() {
        assert_eq!(index[row], d.event_index as f64, "row {row}: event index");
        assert_eq!(
            class[row],
            f64::from(d.class),
            "row {row} (event {}): class",
            d.event_index
        );
        assert_eq!(verdict[row], f64::from(d.verdict), "row {row}: verdict");
        assert_eq!(reason[row], f64::from(d.reason), "row {row}: reason");
        match d.ln_k() {
            Some(v) => assert_eq!(lnk[row], v, "row {row}: ln K"),
            None => assert!(lnk[row].is_nan(), "row {row}: no ln K"),
        }
        f.contour(row, &mut c).unwrap();
        assert_eq!(c, contours[d.event_index as usize], "row {row}: contour");
    }
}

fn dclab_check(path: &Path) {
    let Some(py) = std::env::var_os("GUVSORT_PYTHON") else {
        println!(
            "SKIPPED: dclab check of {}: GUVSORT_PYTHON is not set",
            path.display()
        );
        return;
    };
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/check_dclab.py");
    let o = Command::new(py)
        .arg(script)
        .arg(path)
        .output()
        .expect("run check_dclab.py");
    let out = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    println!("{out}");
    assert!(
        o.status.success(),
        "check_dclab.py failed on {}:\n{out}",
        path.display()
    );
}

#[test]
fn serve_record_in_process() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run1.rtdc");
    let sim = simulate(Scene::Mixed, 500, 3);
    let contours: Vec<_> = sim.events.iter().map(|e| e.contour.clone()).collect();
    let p = prefix("serve_record_in_process");
    let mut cfg = scene_config(&p, "rec1");
    cfg.record.path = Some(out.clone());
    cfg.record.flush_every_events = 128;
    let n = contours.len() as u64;
    let serve_cfg = cfg.clone();
    let server = std::thread::spawn(move || {
        serve::serve(
            &serve_cfg,
            ServeOptions {
                max_events: Some(n),
                ..ServeOptions::default()
            },
        )
    });
    let st = replay(&p, "rec1", &contours, &sim.meta);
    let summary = server.join().unwrap().unwrap();
    let want = recordable(&st);

    let rec = summary.record.expect("a recording");
    assert_eq!(rec.path, out);
    assert_eq!(
        summary.record_dropped, 0,
        "a 500-event replay fits the recorder's queue"
    );
    assert_eq!(rec.events, want.len());
    assert!(summary.recovered.is_none());
    assert_rows_are(&out, &want, &contours);
    assert!(
        record::segments(&out).unwrap().is_empty(),
        "segments merged and removed"
    );

    let f = RtdcFile::open(&out).unwrap();
    assert_eq!(
        f.meta().pixel_size_um,
        sim.meta.pixel_size_um,
        "pixel size from the measurement"
    );
    assert_eq!(f.meta().channel_width_um, sim.meta.channel_width_um);
    assert_eq!(f.meta().flow_rate_ul_s, sim.meta.flow_rate_ul_s);
    let config = record::read_log(&out, "guvsort-config")
        .expect("config log")
        .join("\n");
    let back = SorterConfig::from_toml(&config, "config log")
        .expect("the config log is the effective TOML config");
    assert_eq!(back, cfg);
    let pop = record::read_log(&out, "guvsort-population")
        .expect("final report log")
        .join("\n");
    let v: serde_json::Value = serde_json::from_str(&pop).unwrap();
    assert_eq!(v["events_in"].as_u64(), Some(n), "the final report: {v}");
    dclab_check(&out);
}

/// Index lines (complete ones) of the recording's segment index: events per segment.
fn segment_events(index: &Path) -> Vec<usize> {
    let text = std::fs::read_to_string(index).unwrap_or_default();
    let complete = &text[..text.rfind('\n').map_or(0, |i| i + 1)];
    complete
        .lines()
        .filter(|l| !l.starts_with('#'))
        .filter_map(|l| l.split('\t').nth(3)?.parse().ok())
        .collect()
}

#[test]
fn serve_record_survives_sigkill() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("killed.rtdc");
    let sim = simulate(Scene::Mixed, 450, 5);
    let contours: Vec<_> = sim.events.iter().map(|e| e.contour.clone()).collect();
    let p = prefix("serve_record_survives_sigkill");
    let mut cfg = scene_config(&p, "kill1");
    cfg.record.flush_every_events = 100;
    // No time-based flush during the test: the events after the last full segment are
    // in the open segment at the kill, and lost.
    cfg.record.flush_every_ms = 600_000;
    let scene = dir.path().join("scene.toml");
    std::fs::write(&scene, toml::to_string(&cfg).unwrap()).unwrap();
    let mut child = Command::new(EXE)
        .args(["serve", "--config"])
        .arg(&scene)
        .arg("--record")
        .arg(&out)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let st = replay(&p, "kill1", &contours, &sim.meta);
    let want = recordable(&st);
    // Bounded wait until the recorder has closed every full segment, then kill.
    let full = want.len() / 100;
    let t0 = Instant::now();
    while segment_events(&dir.path().join("killed.segments.tsv")).len() < full {
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "segments not flushed: {:?}",
            segment_events(&dir.path().join("killed.segments.tsv"))
        );
        assert!(child.try_wait().unwrap().is_none(), "serve exited early");
        std::thread::sleep(Duration::from_millis(20));
    }
    child.kill().unwrap(); // SIGKILL
    let status = child.wait().unwrap();
    assert!(!status.success(), "killed, not finished: {status:?}");
    assert!(!out.exists(), "no merged file after a kill");

    let flushed: usize = segment_events(&dir.path().join("killed.segments.tsv"))
        .iter()
        .sum();
    assert_eq!(flushed, full * 100, "full segments of 100 events each");
    let segs = record::segments(&out).unwrap();
    assert_eq!(segs.len(), full);
    for s in &segs {
        RtdcFile::open(s).expect("every closed segment is a complete file");
    }
    let r = record::recover(&out).unwrap();
    assert_eq!(r.events, flushed, "every event up to the last flush");
    assert!(r.events >= 400);
    assert_rows_are(&out, &want[..flushed], &contours);
    dclab_check(&out);
}

#[test]
fn serve_recovers_leftover_segments_at_start() {
    // A crashed run's segments at the path (made by a recorder dropped unfinished)
    // are recovered into the final file, moved aside, and said so on stderr.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("again.rtdc");
    let sim = simulate(Scene::Mixed, 300, 9);
    let contours: Vec<_> = sim.events.iter().map(|e| e.contour.clone()).collect();
    let p = prefix("serve_recovers_leftover_segments_at_start");
    let mut cfg = scene_config(&p, "again");
    cfg.record.path = Some(out.clone());
    cfg.record.flush_every_events = 50;
    // Leftovers: a recorder at the path that was dropped without finish.
    {
        let meta = guvsort::io::rtdc_write::WriteMeta::channel(
            "x",
            0.34,
            20.0,
            0.08,
            "CellCarrierB",
            24.0,
        );
        let rec = record::Recorder::start(record::RecorderConfig {
            flush_every_events: 10,
            ..record::RecorderConfig::new(&out, meta, "x = 1")
        })
        .unwrap();
        let tx = rec.sender();
        let mut fx = guvsort::features::FeatureExtractor::new();
        for (i, c) in contours.iter().take(20).enumerate() {
            let shape = fx.compute(c, 0.34).unwrap_or_default();
            let ev = guvsort_proto::ContourEvent::new(1, i as u64, 0, 0);
            let d = SortDecision::new(&ev, guvsort_proto::Verdict::NoSort, ReasonCode::NOT_TARGET);
            assert!(tx.try_record(
                &record::EventRecord {
                    features: guvsort::io::rtdc_write::EventFeatures {
                        shape,
                        frame: i as u64,
                        time_s: 0.0
                    },
                    decision: d
                },
                c
            ));
        }
        let t0 = Instant::now();
        while tx.stats().flushed < 20 {
            assert!(t0.elapsed() < Duration::from_secs(30));
            std::thread::sleep(Duration::from_millis(10));
        }
        drop(tx);
        drop(rec);
    }
    assert_eq!(record::segments(&out).unwrap().len(), 2);
    let serve_cfg = cfg.clone();
    let server = std::thread::spawn(move || {
        serve::serve(
            &serve_cfg,
            ServeOptions {
                max_events: Some(100),
                ..ServeOptions::default()
            },
        )
    });
    let st = replay(&p, "again", &contours[..100], &sim.meta);
    let s = server.join().unwrap().unwrap();
    let recovered = s.recovered.expect("leftovers recovered at start");
    assert_eq!(recovered.events, 20);
    assert_eq!(recovered.path, dir.path().join("again.recovered-1.rtdc"));
    assert_eq!(RtdcFile::open(&recovered.path).unwrap().len(), 20);
    assert_rows_are(&out, &recordable(&st), &contours);
}

#[test]
fn analyze_export_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("m.rtdc");
    let out = dir.path().join("m.export.rtdc");
    let sim = simulate(Scene::Mixed, 600, 11);
    guvsort::simulate::write(&sim, &input).unwrap();
    let o = Command::new(EXE)
        .arg("analyze")
        .arg(&input)
        .args(["--components", "3", "--json", "--export"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let json: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();

    // The same analysis, independently, in this process.
    let meas = Measurement::resolve(&sim.meta, &Overrides::default()).unwrap();
    let contours: Vec<_> = sim.events.iter().map(|e| e.contour.clone()).collect();
    let a = analysis::analyze(
        &analysis::measure(contours.iter().map(Vec::as_slice), meas.pixel_size_um),
        &meas,
        &AnalysisConfig {
            components: Components::Fixed(3),
            ..AnalysisConfig::default()
        },
    )
    .unwrap();

    let mut f = RtdcFile::open(&out).unwrap();
    assert_eq!(f.len(), sim.events.len(), "every event exported");
    let (lnk, class, post, verdict, reason, index, flags) = (
        column(&f, 0),
        column(&f, 2),
        column(&f, 3),
        column(&f, 4),
        column(&f, 5),
        column(&f, 7),
        column(&f, 9),
    );
    let mut c = Vec::new();
    let (mut classified, mut rejected) = (0, 0);
    for (i, r) in a.per_event.iter().enumerate() {
        assert_eq!(index[i], i as f64);
        assert_eq!(
            class[i],
            r.class.map_or(-1.0, |c| c as f64),
            "event {i}: class"
        );
        match r.posterior {
            Some(p) => assert_eq!(post[i], p, "event {i}: posterior"),
            None => assert!(post[i].is_nan()),
        }
        match r.ln_k {
            Some(v) => assert_eq!(lnk[i], v, "event {i}: ln K"),
            None => assert!(lnk[i].is_nan()),
        }
        assert_eq!(flags[i], f64::from(r.flags.0), "event {i}: law flags");
        if r.reject.is_some() {
            rejected += 1;
            assert_eq!(verdict[i], 2.0, "event {i}: rejected");
            assert!(
                reason[i] != guvsort::io::export::REASON_NOT_APPLICABLE
                    && ReasonCode::from_u16(reason[i] as u16)
                        .is_some_and(|c| c.name().starts_with("REJECT_")),
                "event {i}: reason {}",
                reason[i]
            );
        } else {
            assert_eq!(
                (verdict[i], reason[i]),
                (
                    guvsort::io::export::VERDICT_NOT_APPLICABLE,
                    guvsort::io::export::REASON_NOT_APPLICABLE
                )
            );
        }
        if r.class.is_some() {
            classified += 1;
        }
        f.contour(i, &mut c).unwrap();
        assert_eq!(c, contours[i], "event {i}: contour");
    }
    assert!(
        classified > 500 && rejected > 0,
        "classified {classified}, rejected {rejected}"
    );
    let log = record::read_log(&out, "guvsort-analysis")
        .expect("analysis log")
        .join("\n");
    assert_eq!(
        serde_json::from_str::<serde_json::Value>(&log).unwrap(),
        json,
        "the log is the analysis JSON"
    );
    // The export is itself a measurement the analysis reads to the same result.
    let o2 = Command::new(EXE)
        .arg("analyze")
        .arg(&out)
        .args(["--components", "3", "--json"])
        .output()
        .unwrap();
    assert!(
        o2.status.success(),
        "{}",
        String::from_utf8_lossy(&o2.stderr)
    );
    let again: serde_json::Value = serde_json::from_slice(&o2.stdout).unwrap();
    assert_eq!(again["populations"], json["populations"]);
    dclab_check(&out);
}
