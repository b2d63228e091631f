//! The checks behind each fuzz target, as plain functions on bytes.
//!
//! Shared by the libFuzzer targets (`fuzz/fuzz_targets/*.rs`) and by the regression
//! test of the main crate (`tests/it/fuzz_regressions.rs`, which includes this module by
//! path), so a committed crasher is replayed through exactly the checks that found
//! it. No dependency beyond `guvsort` and `guvsort-proto`: inputs are decoded by
//! hand with [`Bytes`].
#![allow(dead_code)]

pub mod config_parse;
pub mod features_contour;
pub mod proto_decode;
pub mod rtdc_open;
pub mod trace_mask;
pub mod tsv_read;

/// A cursor over fuzzer bytes; reads past the end give zeros.
pub struct Bytes<'a>(pub &'a [u8]);

impl<'a> Bytes<'a> {
    pub fn u8(&mut self) -> u8 {
        match self.0.split_first() {
            Some((&b, rest)) => {
                self.0 = rest;
                b
            }
            None => 0,
        }
    }
    pub fn take<const N: usize>(&mut self) -> [u8; N] {
        let mut a = [0u8; N];
        for b in a.iter_mut() {
            *b = self.u8();
        }
        a
    }
    pub fn u16(&mut self) -> u16 {
        u16::from_le_bytes(self.take())
    }
    pub fn i16(&mut self) -> i16 {
        i16::from_le_bytes(self.take())
    }
    pub fn i32(&mut self) -> i32 {
        i32::from_le_bytes(self.take())
    }
    pub fn f64(&mut self) -> f64 {
        f64::from_le_bytes(self.take())
    }
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }
    pub fn rest(&mut self) -> &'a [u8] {
        std::mem::take(&mut self.0)
    }
}

/// Asserts that every feature is finite, D in [0, 1), area_ratio ≥ 0, areas and
/// sizes positive.
pub fn check_features(f: &guvsort::features::Features, px: f64) {
    for (name, v) in [
        ("area_msd", f.area_msd),
        ("area_cvx", f.area_cvx),
        ("area_um", f.area_um),
        ("perimeter_cvx", f.perimeter_cvx),
        ("deform", f.deform),
        ("area_ratio", f.area_ratio),
        ("pos_x", f.pos_x),
        ("pos_y", f.pos_y),
        ("size_x", f.size_x),
        ("size_y", f.size_y),
    ] {
        assert!(v.is_finite(), "{name} = {v} (px {px}) in {f:?}");
    }
    assert!(
        (0.0..1.0).contains(&f.deform),
        "deform {} in {f:?}",
        f.deform
    );
    assert!(f.area_ratio >= 0.0, "{f:?}");
    assert!(
        f.area_msd > 0.0 && f.area_cvx > 0.0 && f.perimeter_cvx > 0.0,
        "{f:?}"
    );
    assert!(f.size_x > 0.0 && f.size_y > 0.0, "{f:?}");
}

/// A per-process scratch file for targets that need a path, in /dev/shm if present.
pub fn scratch_path(tag: &str, ext: &str) -> std::path::PathBuf {
    let dir = if std::path::Path::new("/dev/shm").is_dir() {
        std::path::PathBuf::from("/dev/shm")
    } else {
        std::env::temp_dir()
    };
    dir.join(format!("guvsort-fuzz-{tag}-{}.{ext}", std::process::id()))
}
