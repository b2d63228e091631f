//! The `guvsort` binary as a user runs it: `demo`, `simulate` + `analyze` on the
//! synthetic scenes against their ground truth, error exits, and every `--help`.

use crate::cmd::guvsort;
use std::path::{Path, PathBuf};

fn ok_json(args: &[&str]) -> serde_json::Value {
    let o = guvsort(args);
    let (out, err) = (
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr),
    );
    assert_eq!(o.status.code(), Some(0), "guvsort {args:?}: {err}");
    serde_json::from_str(&out).unwrap_or_else(|e| panic!("guvsort {args:?}: not JSON ({e}): {out}"))
}

fn simulated(dir: &Path, scene: &str, n: usize) -> PathBuf {
    let p = dir.join(format!("{scene}.rtdc"));
    crate::cmd::simulate(&p, scene, n, 1);
    p
}

fn vesicle_ks(a: &serde_json::Value) -> Vec<f64> {
    a["populations"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|p| p["role"] == "vesicle")
        .map(|p| p["k_collective"].as_f64().expect("k_collective"))
        .collect()
}

/// The per-event table of `analyze --events`: header → column index, rows.
fn events_table(p: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(p).unwrap();
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .unwrap()
        .split('\t')
        .map(str::to_string)
        .collect();
    let rows = lines
        .map(|l| l.split('\t').map(str::to_string).collect::<Vec<_>>())
        .collect::<Vec<_>>();
    (header, rows)
}

fn col(header: &[String], name: &str) -> usize {
    header
        .iter()
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("no column {name} in {header:?}"))
}

#[allow(dead_code)] // only the demo tests (transport features) use it
fn assert_latency(v: &serde_json::Value) {
    for k in ["p50", "p90", "p99", "p999", "max", "n"] {
        assert!(v[k].as_u64().is_some(), "latency field {k} missing: {v}");
    }
}

/// `guvsort demo --json` at its default rate (4000 events/s). In a debug build on a
/// shared machine the sorter may not keep up: the events service then loses the oldest
/// events by design (counted as drops), so only the accounting and the fields are
/// checked here; the agreement is checked with flow control below.
#[cfg(feature = "iceoryx2")]
#[test]
fn demo_json_accounts_for_every_event() {
    let d = ok_json(&["demo", "--json"]);
    let (inn, dec, drops) = (
        d["events_in"].as_u64().unwrap(),
        d["decisions"].as_u64().unwrap(),
        d["drops"].as_u64().unwrap(),
    );
    println!("demo: events_in {inn} decisions {dec} drops {drops} agreement {} over {} events, latency {}", d["agreement_with_batch"], d["agreement_events"], d["latency_us"]);
    assert_eq!(inn, 2000);
    assert_eq!(inn, dec + drops);
    assert_latency(&d["latency_us"]);
    assert!(d["decision_age_at_gate_us"].is_object());
    // No agreement number without live classifications (never a misleading 0).
    match d["agreement_events"].as_u64().unwrap() {
        0 => assert!(d["agreement_with_batch"].is_null(), "{d}"),
        n if n >= 500 => assert!(d["agreement_with_batch"].as_f64().unwrap() >= 0.99, "{d}"),
        _ => assert!(d["agreement_with_batch"].as_f64().is_some()),
    }
}

/// The demo with flow control (`--rate max`): nothing lost, agreement ≥ 99 %.
#[cfg(feature = "iceoryx2")]
#[test]
fn demo_json_agrees_with_the_batch_analysis() {
    let d = ok_json(&["demo", "--json", "--rate", "max"]);
    println!(
        "demo --rate max: agreement {} over {} events, classes {}",
        d["agreement_with_batch"], d["agreement_events"], d["classes"]
    );
    assert_eq!(d["events_in"], 2000);
    assert_eq!(d["decisions"], 2000);
    assert_eq!(d["drops"], 0);
    assert_latency(&d["latency_us"]);
    assert!(d["agreement_events"].as_u64().unwrap() > 0);
    assert!(d["agreement_with_batch"].as_f64().unwrap() >= 0.99, "{d}");
}

#[test]
fn analyze_dopc_recovers_k() {
    let dir = tempfile::tempdir().unwrap();
    let f = simulated(dir.path(), "dopc", 2000);
    let a = ok_json(&["analyze", f.to_str().unwrap(), "--json"]);
    let ks = vesicle_ks(&a);
    assert_eq!(ks.len(), 1, "{a}");
    let err = (ks[0] - 0.186) / 0.186;
    println!(
        "dopc: combined K {:.4} N/m, {:+.1} % vs 0.186",
        ks[0],
        100.0 * err
    );
    assert!(err.abs() < 0.10);
}

#[test]
fn analyze_mixed_three_components_recovers_both_populations() {
    let dir = tempfile::tempdir().unwrap();
    let f = simulated(dir.path(), "mixed", 2000);
    let ev = dir.path().join("mixed-events.tsv");
    let a = ok_json(&[
        "analyze",
        f.to_str().unwrap(),
        "--components",
        "3",
        "--json",
        "--events",
        ev.to_str().unwrap(),
    ]);
    let pops = a["populations"].as_array().unwrap();
    assert_eq!(pops.len(), 3, "{a}");
    assert_eq!(pops[0]["role"], "outlier");
    let ks = vesicle_ks(&a);
    assert_eq!(ks.len(), 2);
    for (k, truth) in ks.iter().zip([0.186, 2.5]) {
        println!(
            "mixed: K {k:.4} N/m, {:+.1} % vs {truth}",
            100.0 * (k / truth - 1.0)
        );
        assert!((k / truth - 1.0).abs() < 0.15, "K {k} vs truth {truth}");
    }
    // Classes are in order of mean ln K: 0 outlier, 1 DOPC, 2 SM/Chol — the codes of
    // the ground truth in userdef1.
    let truth = guvsort::io::rtdc::RtdcFile::open(&f)
        .unwrap()
        .feature("userdef1")
        .unwrap()
        .expect("userdef1");
    let (h, rows) = events_table(&ev);
    assert_eq!(rows.len(), truth.len());
    let (ci, ii) = (col(&h, "class"), col(&h, "index"));
    let (mut right, mut total) = (0, 0);
    for r in &rows {
        let i: usize = r[ii].parse().unwrap();
        let t = truth[i] as i64;
        if t == 0 || r[ci].is_empty() {
            continue; // outliers, and events the filters rejected
        }
        total += 1;
        if r[ci].parse::<i64>().unwrap() == t {
            right += 1;
        }
    }
    let frac = right as f64 / total as f64;
    println!("mixed: {right}/{total} = {frac:.4} of the classified non-outlier events in their true class");
    assert!(total > 1500);
    assert!(frac >= 0.95);
}

#[test]
fn analyze_smchol_counts_censored_events() {
    let dir = tempfile::tempdir().unwrap();
    let f = simulated(dir.path(), "smchol", 2000);
    let ev = dir.path().join("smchol-events.tsv");
    let a = ok_json(&[
        "analyze",
        f.to_str().unwrap(),
        "--json",
        "--events",
        ev.to_str().unwrap(),
    ]);
    let ks = vesicle_ks(&a);
    assert_eq!(ks.len(), 1);
    let censored = a["events"]["censored"].as_u64().unwrap();
    println!("smchol: K {:.3} N/m, {censored} censored events", ks[0]);
    assert!(
        (1.5..=3.6).contains(&ks[0]),
        "K {} outside 1.5–3.6 N/m",
        ks[0]
    );
    assert!(censored > 0);
    let (h, rows) = events_table(&ev);
    let (fl, rj) = (col(&h, "flags"), col(&h, "reject"));
    // events.censored counts the censored events that were used (not rejected by a
    // filter); a rejected event keeps its law flags in the table too.
    let flagged = rows
        .iter()
        .filter(|r| r[rj] == "-" && r[fl].split(',').any(|x| x == "stiff_censored"))
        .count() as u64;
    assert_eq!(
        flagged, censored,
        "used rows flagged stiff_censored vs events.censored"
    );
    // Censored events are kept and classified (given to the stiffest class).
    let ci = col(&h, "class");
    assert!(rows
        .iter()
        .filter(|r| r[rj] == "-" && r[fl].contains("stiff_censored"))
        .all(|r| !r[ci].is_empty()));
}

fn assert_bad_input(args: &[&str], needle: &str) {
    let o = guvsort(args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(3), "guvsort {args:?}: {err}");
    assert!(
        err.contains(needle),
        "guvsort {args:?}: message does not name {needle:?}: {err}"
    );
}

#[test]
fn bad_input_exits_3_with_a_message_naming_the_problem() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nope.rtdc");
    assert_bad_input(&["analyze", missing.to_str().unwrap()], "nope.rtdc");
    let not_hdf5 = dir.path().join("text.rtdc");
    std::fs::write(&not_hdf5, "this is not an HDF5 file\n").unwrap();
    assert_bad_input(&["analyze", not_hdf5.to_str().unwrap()], "text.rtdc");
    // A table export without any metadata: each missing value is named with its flag,
    // one at a time, until all are given.
    let tsv = dir.path().join("export.tsv");
    std::fs::write(&tsv, "area_um\tdeform\n100\t0.01\n120\t0.012\n").unwrap();
    let t = tsv.to_str().unwrap();
    assert_bad_input(&["analyze", t], "--pixel-size");
    assert_bad_input(&["analyze", t, "--pixel-size", "0.34"], "--flow-rate");
    assert_bad_input(
        &["analyze", t, "--pixel-size", "0.34", "--flow-rate", "0.04"],
        "--channel-width",
    );
    assert_bad_input(
        &[
            "analyze",
            t,
            "--pixel-size",
            "0.34",
            "--flow-rate",
            "0.04",
            "--channel-width",
            "20",
        ],
        "--medium",
    );
    let meta = [
        "--pixel-size",
        "0.34",
        "--flow-rate",
        "0.16",
        "--channel-width",
        "20",
        "--medium",
        "CellCarrierB",
    ];
    let with = |more: &[&'static str]| {
        let mut a = vec!["analyze", t];
        a.extend_from_slice(&meta);
        a.extend_from_slice(more);
        a
    };
    // A temperature where the medium is not liquid (a slipped decimal point), and one
    // where its extrapolated viscosity would rise with temperature (from 81 °C at
    // 0.16 µL/s in 20 µm): refused, named.
    assert_bad_input(&with(&["--temperature", "240"]), "setup:temperature");
    assert_bad_input(&with(&["--temperature", "95"]), "--temperature");
    // A negative number is a value, not a flag: it reaches the check that names it.
    assert_bad_input(
        &["analyze", t, "--pixel-size", "-1"],
        "pixel size (µm) = -1",
    );
    assert_bad_input(&with(&["--temperature", "-5"]), "setup:temperature");
    // A flow rate in nL/s where µL/s is meant, a channel width in mm: the medium's
    // model would be thinner than water there. Refused, naming both and the flags.
    for (flag, value, named) in [
        (
            "--flow-rate",
            "160",
            "flow rate (µL/s) = 160 through a 20 µm channel",
        ),
        (
            "--channel-width",
            "0.02",
            "= 0.16 through a 0.02 µm channel",
        ),
    ] {
        let mut a = with(&["--temperature", "24"]);
        let at = a.iter().position(|&x| x == flag).unwrap();
        a[at + 1] = value;
        assert_bad_input(&a, named);
        assert_bad_input(&a, "less than water's viscosity");
        assert_bad_input(&a, "give --flow-rate (or --channel-width, or --viscosity)");
    }
    // A filter range that is empty names both ends.
    assert_bad_input(
        &["analyze", t, "--area-min", "300"],
        "--area-min = 300 is not valid (must be below --area-max = 225)",
    );
    // Filters that leave only censored events.
    assert_bad_input(
        &with(&["--temperature", "24", "--max-deform", "0"]),
        "--d-floor",
    );
}

#[test]
fn every_subcommand_has_help() {
    let o = guvsort(&["--help"]);
    assert_eq!(o.status.code(), Some(0));
    let mut subs = vec!["analyze", "simulate", "proto"];
    if cfg!(any(feature = "iceoryx2", feature = "zenoh")) {
        subs.extend(["serve", "replay", "gate", "monitor", "demo"]);
    }
    for sub in subs {
        let o = guvsort(&[sub, "--help"]);
        assert_eq!(
            o.status.code(),
            Some(0),
            "{sub} --help: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        assert!(!o.stdout.is_empty(), "{sub} --help printed nothing");
    }
}

/// Outputs are checked before any work: a missing directory or a directory given as
/// the file is refused with exit 3, naming the option and the path (before, `analyze`
/// analysed every file and then failed to write, `serve --state` ran with a failing
/// state write every few seconds).
#[test]
fn an_output_that_cannot_be_written_is_refused_before_the_work() {
    let dir = tempfile::tempdir().unwrap();
    let m = simulated(dir.path(), "dopc", 60);
    let m = m.to_str().unwrap();
    let lost = dir.path().join("no such dir");
    let into = |f: &str| lost.join(f).to_str().unwrap().to_owned();
    let lost_dir = format!("directory {} does not exist", lost.display());
    for flag in ["--summary", "--events", "--plot", "--export"] {
        assert_bad_input(&["analyze", m, flag, &into("x")], &format!("{flag} "));
        assert_bad_input(&["analyze", m, flag, &into("x")], &lost_dir);
    }
    let here = dir.path().to_str().unwrap();
    assert_bad_input(&["analyze", m, "--events", here], "is a directory");
    // The figure is SVG: another extension is refused, naming it.
    let png = dir.path().join("fig.png");
    assert_bad_input(
        &["analyze", m, "--plot", png.to_str().unwrap()],
        "the figure is SVG; give a .svg file name",
    );
    assert!(!png.exists());
    assert_bad_input(
        &["simulate", "--scene", "dopc", "--out", &into("s.rtdc")],
        &lost_dir,
    );
    if cfg!(any(feature = "iceoryx2", feature = "zenoh")) {
        for flag in ["--state", "--record"] {
            assert_bad_input(&["serve", flag, &into("x")], &lost_dir);
        }
    }
}

/// A negative number after any option is its value, so the check that names the
/// option runs (clap would read `-5` as an unknown flag); and replay's counts refuse 0
/// instead of taking 1.
#[test]
fn negative_and_zero_values_reach_the_checks() {
    let o = guvsort(&[
        "simulate", "--scene", "dopc", "--out", "x.rtdc", "--events", "-5",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("invalid value '-5' for '--events"), "{err}");
    if cfg!(any(feature = "iceoryx2", feature = "zenoh")) {
        let t = if cfg!(feature = "zenoh") {
            "zenoh"
        } else {
            "iceoryx2"
        };
        assert_bad_input(
            &["gate", "--from", t, "--delay-us", "-5"],
            "gate.delay_us = -5",
        );
        let dir = tempfile::tempdir().unwrap();
        let m = simulated(dir.path(), "dopc", 20);
        let m = m.to_str().unwrap();
        assert_bad_input(&["replay", m, "--to", t, "--loop", "0"], "--loop 0");
        assert_bad_input(&["replay", m, "--to", t, "--window", "0"], "--window 0");
        assert_bad_input(&["replay", m, "--to", t, "--timeout", "-1"], "--timeout -1");
        assert_bad_input(
            &["replay", m, "--to", t, "--rate", "-4000"],
            "--rate \"-4000\"",
        );
        assert_bad_input(
            &["monitor", "--events-every", "0", "--http"],
            "--events-every 0",
        );
        assert_bad_input(&["monitor", "--count", "0"], "--count 0");
        // A warm-up the sorter refuses is said before the run (it was the replayer's
        // timeout waiting for a sorter that never started, exit 1).
        assert_bad_input(
            &["demo", "--warmup", "0"],
            "--warmup 0: the live sorter refuses it",
        );
    }
    // A zenoh endpoint that is not one: named, with what one looks like, exit 3 (it
    // was zenoh's message with its source file and line, exit 1).
    if cfg!(feature = "zenoh") {
        assert_bad_input(
            &["monitor", "--connect", "garbage"],
            "zenoh connect endpoint \"garbage\" is not an endpoint: give PROTOCOL/ADDRESS",
        );
    }
}

/// `guvsort proto` prints the layout (all it prints) without `--layout` too, and
/// `--json` alone its JSON form.
#[test]
fn proto_prints_the_layout_without_a_flag() {
    let out = |a: &[&str]| {
        let o = guvsort(a);
        assert_eq!(o.status.code(), Some(0), "{a:?}");
        o.stdout
    };
    let tables = out(&["proto", "--layout"]);
    assert!(String::from_utf8_lossy(&tables).contains("ContourEvent"));
    assert_eq!(out(&["proto"]), tables);
    let json = out(&["proto", "--json"]);
    assert_eq!(json, out(&["proto", "--layout", "--json"]));
    let v: serde_json::Value = serde_json::from_slice(&json).unwrap();
    assert!(v.is_object());
}

/// An .rtdc file of `n` events' features only — what `ds.export.hdf5(…)` of dclab
/// writes by default (no contour, no mask) — with `src`'s metadata: `area_um`, `deform`
/// and, unless `only_required`, `area_ratio`, `area_msd`, `pos_x`, `size_x`, as f64.
fn features_only(src: &Path, out: &Path, only_required: bool) -> usize {
    use guvsort::io::load::load;
    let l = load(src, None, 1, &mut |_, _| {}).unwrap();
    let m = &l.meta;
    let f = rust_hdf5::H5File::create(out).unwrap();
    f.set_attr_numeric("imaging:pixel size", &m.pixel_size_um.unwrap())
        .unwrap();
    f.set_attr_numeric("setup:flow rate", &m.flow_rate_ul_s.unwrap())
        .unwrap();
    f.set_attr_numeric("setup:channel width", &m.channel_width_um.unwrap())
        .unwrap();
    f.set_attr_numeric("setup:temperature", &m.temperature_c.unwrap())
        .unwrap();
    f.set_attr_string("setup:medium", m.medium.as_deref().unwrap())
        .unwrap();
    let ev = f.create_group("events").unwrap();
    let measured: Vec<_> = l.events.iter().map(|e| e.as_ref().unwrap()).collect();
    let mut columns: Vec<(&str, Vec<f64>)> = vec![
        ("area_um", measured.iter().map(|m| m.area_um).collect()),
        ("deform", measured.iter().map(|m| m.deform).collect()),
    ];
    if !only_required {
        columns.extend([
            (
                "area_ratio",
                measured.iter().map(|m| m.area_ratio.unwrap()).collect(),
            ),
            (
                "area_msd",
                measured.iter().map(|m| m.area_msd.unwrap()).collect(),
            ),
            ("pos_x", measured.iter().map(|m| m.pos_x.unwrap()).collect()),
            (
                "size_x",
                measured.iter().map(|m| m.size_x.unwrap()).collect(),
            ),
        ]);
    }
    for (name, v) in &columns {
        ev.new_dataset::<f64>()
            .shape([v.len()])
            .create(name)
            .unwrap()
            .write_raw(v)
            .unwrap();
    }
    f.close().unwrap();
    measured.len()
}

/// A file that stores features but no contours or masks (a dclab export) is analysed
/// from its stored `area_um` and `deform`: the same numbers as from the contours they
/// were computed from, and a warning that says so. `--export` (which writes contours)
/// is refused before the work; a file without `area_um` names the dataset.
#[test]
fn an_rtdc_of_features_only_is_analysed_from_its_stored_features() {
    let d = tempfile::tempdir().unwrap();
    let sim = simulated(d.path(), "mixed", 600);
    let stored = d.path().join("features.rtdc");
    // Every simulated event has a contour: all 600 are written.
    assert_eq!(features_only(&sim, &stored, false), 600);
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let (sim_s, stored_s) = (s(&sim), s(&stored));
    let args = ["analyze", "--components", "3", "--json"];
    let from_contours = ok_json(&[&args[..], &[&sim_s]].concat());
    let from_stored = ok_json(&[&args[..], &[&stored_s]].concat());
    assert_eq!(from_stored["populations"], from_contours["populations"]);
    assert_eq!(from_stored["events"], from_contours["events"]);
    let warnings = from_stored["warnings"].as_array().unwrap();
    assert!(
        warnings[0]
            .as_str()
            .unwrap()
            .contains("stored area_um and deform"),
        "{warnings:?}"
    );
    assert!(!from_contours["warnings"]
        .to_string()
        .contains("stored area_um"));
    // A pixel size other than the file's: said, since the stored area_um is not redone.
    let other = ok_json(&[&args[..], &[&stored_s, "--pixel-size", "0.3"]].concat());
    assert!(
        other["warnings"][1]
            .as_str()
            .unwrap()
            .starts_with("pixel size 0.3 µm given, the file's is 0.34 µm"),
        "{}",
        other["warnings"]
    );
    // Without area_ratio the porosity filter is off (as for a table), and said.
    let bare = d.path().join("bare.rtdc");
    features_only(&sim, &bare, true);
    let b = ok_json(&[&args[..], &[&s(&bare)]].concat());
    assert!(b["warnings"]
        .to_string()
        .contains("porosity filter was not applied"));
    assert_eq!(b["events"]["rejected"].get("porosity"), None);
    // --export needs contours.
    let o = guvsort(&[
        "analyze",
        &stored_s,
        "--export",
        &s(&d.path().join("x.rtdc")),
    ]);
    assert_eq!(o.status.code(), Some(3));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("stores features only"), "{err}");
    assert!(!d.path().join("x.rtdc").exists());
    // Neither contours nor area_um: the dataset is named.
    let none = d.path().join("none.rtdc");
    let f = rust_hdf5::H5File::create(&none).unwrap();
    f.set_attr_numeric("imaging:pixel size", &0.34f64).unwrap();
    let ev = f.create_group("events").unwrap();
    ev.new_dataset::<f64>()
        .shape([3])
        .create("deform")
        .unwrap()
        .write_raw(&[0.01f64, 0.02, 0.03])
        .unwrap();
    f.close().unwrap();
    let o = guvsort(&["analyze", &s(&none)]);
    assert_eq!(o.status.code(), Some(3));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("events/area_um") && err.contains("no contours"),
        "{err}"
    );
}
