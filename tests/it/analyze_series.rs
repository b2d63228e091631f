//! `guvsort analyze` on a measurement series (issue 13): a directory of simulated
//! files plus the real reference files, analysed in parallel, summarised in one
//! table, one JSON document and one plot; each file's result equal to its
//! single-file analysis; `--events` written also when no event passes the filters.

use crate::cmd::{guvsort, simulate};
use std::path::{Path, PathBuf};
use std::process::Output;

fn real_files() -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/rtdc");
    let mut v: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "rtdc"))
        .collect();
    v.sort();
    assert!(!v.is_empty(), "no real .rtdc file in {}", dir.display());
    v
}

/// 3 scenes × 4 seeds of `n` events, and links to the real files, in `dir`.
fn series_dir(dir: &Path, n: usize) -> (Vec<PathBuf>, Vec<PathBuf>) {
    let mut sim = Vec::new();
    for scene in ["dopc", "smchol", "mixed"] {
        for seed in 1..=4 {
            let p = dir.join(format!("{scene}_{seed}.rtdc"));
            simulate(&p, scene, n, seed);
            sim.push(p);
        }
    }
    let mut real = Vec::new();
    for f in real_files() {
        let link = dir.join(f.file_name().unwrap());
        std::os::unix::fs::symlink(&f, &link).unwrap();
        real.push(link);
    }
    (sim, real)
}

fn json(o: &Output) -> serde_json::Value {
    serde_json::from_slice(&o.stdout).unwrap_or_else(|e| {
        panic!(
            "not JSON ({e}): {}\n{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        )
    })
}

#[test]
fn a_directory_is_one_series_each_file_as_analysed_alone() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("day1");
    std::fs::create_dir(&dir).unwrap();
    let (sim, real) = series_dir(&dir, 200);
    let summary = tmp.path().join("day1.tsv");
    let plot = tmp.path().join("day1.svg");
    let opts = ["--components", "2"];
    let run = |jobs: &str, extra: &[&str]| {
        let mut args = vec!["analyze", dir.to_str().unwrap(), "--json", "--jobs", jobs];
        args.extend_from_slice(&opts);
        args.extend_from_slice(extra);
        guvsort(&args)
    };
    let o = run(
        "2",
        &[
            "--summary",
            summary.to_str().unwrap(),
            "--plot",
            plot.to_str().unwrap(),
        ],
    );
    let v = json(&o);
    let files = v["files"].as_array().unwrap();
    assert_eq!(files.len(), sim.len() + real.len(), "every file listed");
    // Input order: the directory sorted by name.
    let names: Vec<&str> = files.iter().map(|f| f["file"].as_str().unwrap()).collect();
    let mut sorted = names.clone();
    sorted.sort();
    assert_eq!(names, sorted);
    let by_name = |p: &Path| {
        files
            .iter()
            .find(|f| f["file"] == p.display().to_string())
            .unwrap_or_else(|| panic!("{} not in the series", p.display()))
    };
    // Each simulated file: exactly the single-file analysis.
    for p in &sim {
        let f = by_name(p);
        assert_eq!(f["exit_code"], 0, "{f}");
        let mut args = vec!["analyze", p.to_str().unwrap(), "--json"];
        args.extend_from_slice(&opts);
        let alone = guvsort(&args);
        assert_eq!(alone.status.code(), Some(0));
        assert_eq!(f["analysis"], json(&alone), "{}", p.display());
    }
    // Each real file: the exit code and error of its own analysis (these reference
    // files have no vesicle population), listed, not fatal.
    let mut failed = 0;
    for p in &real {
        let f = by_name(p);
        let alone = guvsort(&["analyze", p.to_str().unwrap(), "--components", "2"]);
        let code = alone.status.code().unwrap();
        assert_eq!(f["exit_code"], code, "{f}");
        if code != 0 {
            failed += 1;
            let err = f["error"].as_str().unwrap();
            assert!(
                err.contains(p.file_name().unwrap().to_str().unwrap()),
                "{err}"
            );
        }
    }
    assert_eq!(v["failed"], failed);
    // The exit code is the first failing file's.
    let first = files
        .iter()
        .map(|f| f["exit_code"].as_i64().unwrap())
        .find(|&c| c != 0)
        .unwrap_or(0);
    assert_eq!(i64::from(o.status.code().unwrap()), first);
    // The summary: a header, one row per file × population (one for a file without
    // population), the JSON's rows.
    let text = std::fs::read_to_string(&summary).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split('\t').collect();
    for c in [
        "file",
        "pixel_size_um",
        "flow_rate_ul_s",
        "channel_width_um",
        "viscosity_mpa_s",
        "temperature_c",
        "role",
        "n",
        "weight",
        "lnk_mean",
        "lnk_sd",
        "k_direct_median",
        "k_collective",
        "k_collective_lo",
        "k_collective_hi",
        "n_censored",
        "flags",
        "error",
    ] {
        assert!(header.contains(&c), "summary lacks column {c}");
    }
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split('\t').collect()).collect();
    let json_rows = v["rows"].as_array().unwrap();
    assert_eq!(rows.len(), json_rows.len());
    let want_rows: usize = files
        .iter()
        .map(|f| {
            f["analysis"]["populations"]
                .as_array()
                .map_or(1, |p| p.len().max(1))
        })
        .sum();
    assert_eq!(rows.len(), want_rows);
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    for (r, j) in rows.iter().zip(json_rows) {
        assert_eq!(r.len(), header.len(), "{r:?}");
        assert_eq!(r[col("file")], j["file"].as_str().unwrap());
        match j["k_collective"].as_f64() {
            Some(k) => assert_eq!(r[col("k_collective")].parse::<f64>().unwrap(), k),
            None => assert_eq!(r[col("k_collective")], ""),
        }
    }
    for p in &sim {
        let a = &by_name(p)["analysis"];
        let mine: Vec<_> = json_rows
            .iter()
            .filter(|r| r["file"] == p.display().to_string())
            .collect();
        assert_eq!(mine.len(), a["populations"].as_array().unwrap().len());
        for (r, pop) in mine.iter().zip(a["populations"].as_array().unwrap()) {
            assert_eq!(r["k_collective"], pop["k_collective"]);
            assert_eq!(r["lnk_mean"], pop["lnk_mean"]);
            assert_eq!(r["viscosity_mpa_s"], a["measurement"]["viscosity_mpa_s"]);
        }
    }
    let svg = std::fs::read_to_string(&plot).unwrap();
    assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
    for p in sim.iter().chain(&real) {
        assert!(svg.contains(p.file_name().unwrap().to_str().unwrap()));
    }
    // One worker gives the same series.
    let one = json(&run("1", &[]));
    assert_eq!(one["files"], v["files"]);
    assert_eq!(one["rows"], v["rows"]);
}

#[test]
fn a_missing_file_in_a_series_is_listed_and_the_others_analysed() {
    let tmp = tempfile::tempdir().unwrap();
    let good = tmp.path().join("dopc.rtdc");
    simulate(&good, "dopc", 200, 2);
    let missing = tmp.path().join("missing.rtdc");
    let o = guvsort(&[
        "analyze",
        missing.to_str().unwrap(),
        good.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(
        o.status.code(),
        Some(3),
        "the first failure's code (bad input)"
    );
    let v = json(&o);
    assert_eq!(v["failed"], 1);
    assert_eq!(v["files"][0]["exit_code"], 3);
    assert!(v["files"][0]["error"]
        .as_str()
        .unwrap()
        .contains("missing.rtdc"));
    assert_eq!(v["files"][1]["exit_code"], 0);
    assert!(!v["files"][1]["analysis"]["populations"]
        .as_array()
        .unwrap()
        .is_empty());
    // Per-file outputs are refused for a series, with the reason.
    let o = guvsort(&[
        "analyze",
        good.to_str().unwrap(),
        good.to_str().unwrap(),
        "--events",
        "x.tsv",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--summary"));
}

/// The series table prints each file's warnings under it, as `analyze FILE` does, and
/// a K without an interval without an empty "(-–-)".
#[test]
fn the_series_table_says_each_files_warnings() {
    let tmp = tempfile::tempdir().unwrap();
    let (big, tiny) = (tmp.path().join("big.rtdc"), tmp.path().join("tiny.rtdc"));
    simulate(&big, "dopc", 300, 2);
    simulate(&tiny, "dopc", 6, 2);
    let o = guvsort(&["analyze", big.to_str().unwrap(), tiny.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0));
    let out = String::from_utf8_lossy(&o.stdout);
    let warned: Vec<&str> = out.lines().filter(|l| l.contains(": warning: ")).collect();
    assert!(
        warned
            .iter()
            .any(|l| l.trim_start().starts_with("tiny.rtdc: warning: ")
                && l.contains("free parameters")),
        "{out}"
    );
    assert!(
        !warned
            .iter()
            .any(|l| l.contains("big.rtdc") && l.contains("free parameters")),
        "{out}"
    );
    assert!(!out.contains("(-–-)"), "{out}");
}

#[test]
fn events_are_written_when_no_event_passes_the_filters() {
    let beads =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/rtdc/calibration_beads.rtdc");
    let tmp = tempfile::tempdir().unwrap();
    let ev = tmp.path().join("beads.tsv");
    // The file has no setup:temperature: given here, so that the metadata resolves
    // and it is the filters that reject every event (beads are too small and round).
    let o = guvsort(&[
        "analyze",
        beads.to_str().unwrap(),
        "--temperature",
        "23",
        "--events",
        ev.to_str().unwrap(),
    ]);
    assert_eq!(
        o.status.code(),
        Some(4),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let text = std::fs::read_to_string(&ev).expect("--events written on exit 4");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split('\t').collect();
    let reject = header.iter().position(|h| *h == "reject").unwrap();
    let area = header.iter().position(|h| *h == "area_um").unwrap();
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split('\t').collect()).collect();
    // One row per event of the file, each with the filter that rejected it.
    let n = rust_hdf5_len(&beads);
    assert_eq!(rows.len(), n);
    for r in &rows {
        assert_ne!(r[reject], "-", "{r:?}");
        assert!(r[reject].len() > 1);
    }
    // Events with a contour have their measured area.
    assert!(rows.iter().any(|r| r[area].parse::<f64>().is_ok()));
}

/// The event count of an .rtdc file, by guvsort's reader.
fn rust_hdf5_len(p: &Path) -> usize {
    guvsort::io::rtdc::RtdcFile::open(p).unwrap().len()
}
