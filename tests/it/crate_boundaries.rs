//! The crates' forbidden dependency directions (ARCHITECTURE.md, "Crates"), read from
//! their manifests: Cargo then enforces them in the code (a crate cannot name what it
//! does not depend on). `cargo tree -p guvsort-core -e normal` shows the same.

use std::collections::BTreeSet;
use std::path::Path;

/// The `[dependencies]` (normal, not dev) of the manifest at `rel` (from the repo root).
fn normal_deps(rel: &str) -> BTreeSet<String> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(rel);
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let v: toml::Table = text
        .parse()
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    v.get("dependencies")
        .and_then(toml::Value::as_table)
        .map(|t| t.keys().cloned().collect())
        .unwrap_or_default()
}

/// core: the science without I/O, transports or command-line crates — proto and a
/// short list of small pure crates, nothing else.
#[test]
fn core_depends_on_proto_and_small_pure_crates_only() {
    let deps = normal_deps("core/Cargo.toml");
    let allowed: BTreeSet<String> = [
        "guvsort-proto",
        "serde",
        "serde_json",
        "serde_path_to_error",
        "toml",
        "thiserror",
        "crossbeam-channel",
        "libc",
    ]
    .map(String::from)
    .into();
    let extra: Vec<_> = deps.difference(&allowed).collect();
    assert!(
        extra.is_empty(),
        "guvsort-core must not depend on {extra:?} (only {allowed:?}): I/O, transports and the command line belong to the guvsort crate"
    );
    assert!(deps.contains("guvsort-proto"));
}

/// proto: the wire crate that acquisition software links alone — serde and,
/// optionally, iceoryx2 for its type names; no guvsort crate.
#[test]
fn proto_depends_on_no_guvsort_crate() {
    let deps = normal_deps("proto/Cargo.toml");
    let allowed: BTreeSet<String> = ["serde", "iceoryx2"].map(String::from).into();
    let extra: Vec<_> = deps.difference(&allowed).collect();
    assert!(
        extra.is_empty(),
        "guvsort-proto must not depend on {extra:?}"
    );
}

/// The guvsort crate builds on core (one copy of the science), and only the guvsort
/// crate has HDF5 and the transports.
#[test]
fn guvsort_uses_core_and_holds_the_heavy_parts() {
    let deps = normal_deps("Cargo.toml");
    for d in [
        "guvsort-core",
        "guvsort-proto",
        "rust-hdf5",
        "iceoryx2",
        "zenoh",
        "clap",
    ] {
        assert!(deps.contains(d), "guvsort should depend on {d}: {deps:?}");
    }
}
