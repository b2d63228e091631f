//! Mask → contour → features; see `harness/trace_mask.rs`.
#![no_main]
#[path = "../harness/mod.rs"]
mod harness;
libfuzzer_sys::fuzz_target!(|data: &[u8]| harness::trace_mask::run(data));
