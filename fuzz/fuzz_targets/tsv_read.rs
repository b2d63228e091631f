//! Text → feature table; see `harness/tsv_read.rs`.
#![no_main]
#[path = "../harness/mod.rs"]
mod harness;
use std::sync::OnceLock;
static P: OnceLock<std::path::PathBuf> = OnceLock::new();
libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    harness::tsv_read::run_at(data, P.get_or_init(|| harness::scratch_path("tsv", "tsv")))
});
