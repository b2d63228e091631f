//! Running the `guvsort` binary as a user does, for the tests of its commands.

use std::path::Path;
use std::process::{Command, Output};

/// `guvsort ARGS…`, its output captured.
pub fn guvsort(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_guvsort"))
        .args(args)
        .env("IOX2_LOG_LEVEL", "Error")
        .output()
        .expect("run guvsort")
}

/// `guvsort simulate` of `n` events of `scene` with `seed` into `out`; panics with
/// its stderr when it fails.
pub fn simulate(out: &Path, scene: &str, n: usize, seed: u64) {
    let o = guvsort(&[
        "simulate",
        "--scene",
        scene,
        "--events",
        &n.to_string(),
        "--seed",
        &seed.to_string(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "simulate {scene}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}
