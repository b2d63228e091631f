//! TOML text → scene config; see `harness/config_parse.rs`.
#![no_main]
#[path = "../harness/mod.rs"]
mod harness;
libfuzzer_sys::fuzz_target!(|data: &[u8]| harness::config_parse::run(data));
