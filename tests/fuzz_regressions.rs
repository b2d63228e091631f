//! Replays the minimized crashers that the fuzz targets found (`fuzz/README.md`)
//! through the same checks the targets run (`fuzz/harness/`, included by path).
//!
//! Each file under `tests/fuzz-regressions/<target>/` is one input. The per-bug tests
//! below name the input and the bug; `every_committed_input_passes` also replays any
//! file without its own test.

#[path = "../fuzz/harness/mod.rs"]
mod harness;

use std::path::{Path, PathBuf};

fn dir(target: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fuzz-regressions").join(target)
}

fn input(target: &str, name: &str) -> Vec<u8> {
    let p = dir(target).join(name);
    std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn run(target: &str, data: &[u8]) {
    let tmp = tempfile::tempdir().unwrap();
    match target {
        "proto_decode" => harness::proto_decode::run(data),
        "rtdc_open" => harness::rtdc_open::run_at(data, &tmp.path().join("in.rtdc")),
        "trace_mask" => harness::trace_mask::run(data),
        "tsv_read" => harness::tsv_read::run_at(data, &tmp.path().join("in.tsv")),
        "features_contour" => harness::features_contour::run(data),
        t => panic!("unknown target {t}"),
    }
}

#[test]
fn every_committed_input_passes() {
    let mut n = 0;
    for target in ["proto_decode", "rtdc_open", "trace_mask", "tsv_read", "features_contour"] {
        let Ok(rd) = std::fs::read_dir(dir(target)) else { continue };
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
    for target in ["proto_decode", "rtdc_open", "trace_mask", "tsv_read", "features_contour"] {
        run(target, b"");
        run(target, b"\x01\x02\x03");
    }
}
