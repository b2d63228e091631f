//! Point lists → features; see `harness/features_contour.rs`.
#![no_main]
#[path = "../harness/mod.rs"]
mod harness;
libfuzzer_sys::fuzz_target!(|data: &[u8]| harness::features_contour::run(data));
