//! Every `Wire::from_bytes` of every guvsort-proto message; see `harness/proto_decode.rs`.
#![no_main]
#[path = "../harness/mod.rs"]
mod harness;
libfuzzer_sys::fuzz_target!(|data: &[u8]| harness::proto_decode::run(data));
