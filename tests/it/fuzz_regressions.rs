//! Replays the minimized crashers that the fuzz targets found (`fuzz/README.md`)
//! through the same checks the targets run (`fuzz/harness/`, included by path).
//!
//! Each file under `tests/fuzz-regressions/<target>/` is one input. The per-bug tests
//! below name the input and the bug; `every_committed_input_passes` also replays any
//! file without its own test.

#[path = "../../fuzz/harness/mod.rs"]
mod harness;

use std::path::{Path, PathBuf};

fn dir(target: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fuzz-regressions")
        .join(target)
}

fn input(target: &str, name: &str) -> Vec<u8> {
    let p = dir(target).join(name);
    std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

const TARGETS: [&str; 6] = [
    "proto_decode",
    "rtdc_open",
    "trace_mask",
    "tsv_read",
    "features_contour",
    "config_parse",
];

fn run(target: &str, data: &[u8]) {
    let tmp = tempfile::tempdir().unwrap();
    match target {
        "proto_decode" => harness::proto_decode::run(data),
        "rtdc_open" => harness::rtdc_open::run_at(data, &tmp.path().join("in.rtdc")),
        "trace_mask" => harness::trace_mask::run(data),
        "tsv_read" => harness::tsv_read::run_at(data, &tmp.path().join("in.tsv")),
        "features_contour" => harness::features_contour::run(data),
        "config_parse" => harness::config_parse::run(data),
        t => panic!("unknown target {t}"),
    }
}

#[test]
fn every_committed_input_passes() {
    let mut n = 0;
    for target in TARGETS {
        let Ok(rd) = std::fs::read_dir(dir(target)) else {
            continue;
        };
        for e in rd {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "md") || !p.is_file() {
                continue;
            }
            eprintln!("replaying {}", p.display());
            run(target, &std::fs::read(&p).unwrap());
            n += 1;
        }
    }
    eprintln!("{n} inputs replayed");
}

#[test]
fn harness_accepts_trivial_inputs() {
    // The checks themselves hold on empty and tiny inputs (guards the harness).
    for target in TARGETS {
        run(target, b"");
        run(target, b"\x01\x02\x03");
    }
}

// ---- features_contour -------------------------------------------------------------

/// geometry.rs: `cross`, `perimeter`, `centroid` took differences of two `i32`
/// coordinates in `i32` ("attempt to subtract with overflow" for points ~2³¹ apart),
/// and `signed_area2` summed in `i64`. Now differences are `i64`, products and sums
/// `i128`.
#[test]
fn features_i32_overflow_far_apart_points() {
    run(
        "features_contour",
        &input("features_contour", "i32_overflow_far_apart_points"),
    );
    use guvsort::features::FeatureExtractor;
    use guvsort::geometry::{shoelace_area, Point};
    let (lo, hi) = (i32::MIN, i32::MAX);
    let tri = [Point::new(lo, lo), Point::new(hi, lo), Point::new(lo, hi)];
    let span = hi as f64 - lo as f64;
    assert_eq!(shoelace_area(&tri), span * span / 2.0);
    let f = FeatureExtractor::new().compute(&tri, 1.0).unwrap();
    assert_eq!(f.size_x, span + 1.0);
    assert_eq!(f.area_cvx, span * span / 2.0);
}

/// features.rs: any finite positive pixel size was accepted, so 2.8e157 µm gave
/// `area_um = inf`. Pixel sizes above `MAX_PIXEL_SIZE_UM` (1000 µm) are now
/// `BadPixelSize`.
#[test]
fn features_infinite_area_at_huge_pixel_size() {
    run(
        "features_contour",
        &input("features_contour", "infinite_area_at_huge_pixel_size"),
    );
    use guvsort::features::{ContourError, FeatureExtractor, MAX_PIXEL_SIZE_UM};
    use guvsort::geometry::Point;
    let sq = [
        Point::new(0, 0),
        Point::new(0, 9),
        Point::new(9, 9),
        Point::new(9, 0),
    ];
    let mut fe = FeatureExtractor::new();
    assert!(fe
        .compute(&sq, MAX_PIXEL_SIZE_UM)
        .unwrap()
        .area_um
        .is_finite());
    let e = fe.compute(&sq, 1e200).unwrap_err();
    assert_eq!(e, ContourError::BadPixelSize(1e200));
    assert!(
        e.to_string()
            .ends_with(" µm is not a positive number of at most 1000 µm"),
        "{e}"
    );
}

// ---- rtdc_open --------------------------------------------------------------------

/// The shared real file, with the first dimension of every 1-D feature's HDF5 chunk
/// (layout message v3: `08 00 18 00`, 4 bytes, `03 02 02`, 8-byte address, then
/// the chunk dimensions as u32) set to `chunk0`. `None` where the shared data is not
/// laid out beside the repository.
fn beads_with_chunk_dim(chunk0: u32) -> Option<Vec<u8>> {
    let p =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/rtdc/calibration_beads.rtdc");
    let mut b = std::fs::read(&p).ok()?;
    let mut patched = 0;
    let mut i = 0;
    while i + 27 <= b.len() {
        if b[i..i + 4] == [0x08, 0x00, 0x18, 0x00] && b[i + 8..i + 11] == [0x03, 0x02, 0x02] {
            b[i + 19..i + 23].copy_from_slice(&chunk0.to_le_bytes());
            patched += 1;
        }
        i += 1;
    }
    assert!(patched > 10, "layout messages not found ({patched})");
    Some(b)
}

/// rtdc.rs: a feature whose chunk layout claims 4·10⁹ values (4 bytes changed in a
/// real file; fuzzer input `oom-8d6d8a84…`, 209 kB, not committed since it is the
/// shared file) made rust-hdf5 allocate the 17 GB chunk image
/// (libFuzzer: out-of-memory, malloc(17179637788)). Reads are now refused above
/// `MAX_READ_BYTES`, per dataset and per chunk, with an error naming the dataset.
#[test]
fn rtdc_huge_chunk_claim_is_an_error_not_an_allocation() {
    let Some(bytes) = beads_with_chunk_dim(0xFFFF_1E07) else {
        eprintln!("skipped: ../shared/data/rtdc/calibration_beads.rtdc not found");
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let p = tmp.path().join("huge_chunk.rtdc");
    std::fs::write(&p, &bytes).unwrap();
    run("rtdc_open", &bytes);
    let f = guvsort::io::RtdcFile::open(&p).unwrap();
    let mut refused = 0;
    for name in f.feature_names() {
        match f.feature(&name) {
            Err(e @ guvsort::io::IoError::Dataset { .. }) => {
                let msg = e.to_string();
                assert!(msg.contains(&format!("events/{name}")), "{msg}");
                assert!(
                    msg.contains("exceed the 268435456 bytes read at once"),
                    "{msg}"
                );
                refused += 1;
            }
            other => {
                panic!("feature {name}: expected the chunk claim to be refused, got {other:?}")
            }
        }
    }
    assert!(refused > 10, "{refused}");
}

// ---- config_parse -----------------------------------------------------------------

/// The shipped scene configs pass the `config_parse` checks (parse, validate, TOML
/// round trip), so the target's round-trip check holds on real configs.
#[test]
fn config_parse_checks_hold_on_the_shipped_scenes() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy/scenes");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "toml") {
            let text = std::fs::read(&p).unwrap();
            let s = std::str::from_utf8(&text).unwrap();
            guvsort::service::SorterConfig::from_toml(s, "scene")
                .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            run("config_parse", &text);
            n += 1;
        }
    }
    assert!(n >= 3, "{n} scenes");
}
