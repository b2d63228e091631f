//! Bytes → `.rtdc` file → every contour, mask and feature; see `harness/rtdc_open.rs`.
#![no_main]
#[path = "../harness/mod.rs"]
mod harness;
use std::sync::OnceLock;
static P: OnceLock<std::path::PathBuf> = OnceLock::new();
libfuzzer_sys::fuzz_target!(
    init: harness::rtdc_open::install_hook(),
    |data: &[u8]| harness::rtdc_open::run_at(data, P.get_or_init(|| harness::scratch_path("rtdc", "rtdc")))
);
