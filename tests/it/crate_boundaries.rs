//! The crates' forbidden dependency directions (ARCHITECTURE.md, "Crates"), read from
//! their manifests: Cargo then enforces them in the code (a crate cannot name what it
//! does not depend on). `cargo tree -p CRATE -e normal` shows the same.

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

/// The guvsort crates among `deps`.
fn guvsort_crates(deps: &BTreeSet<String>) -> BTreeSet<String> {
    deps.iter()
        .filter(|d| d.starts_with("guvsort"))
        .cloned()
        .collect()
}

fn set(names: &[&str]) -> BTreeSet<String> {
    names.iter().map(|s| s.to_string()).collect()
}

/// The layering of ARCHITECTURE.md ("Crates"): which guvsort crates each may use.
/// Everything not listed is forbidden: core and transport see only the wire crate, io
/// never a transport or the service, nothing the binary's package.
#[test]
fn each_crate_depends_only_on_the_crates_below_it() {
    let rules: [(&str, &[&str]); 7] = [
        ("proto/Cargo.toml", &[]),
        ("core/Cargo.toml", &["guvsort-proto"]),
        ("transport/Cargo.toml", &["guvsort-proto"]),
        ("io/Cargo.toml", &["guvsort-proto", "guvsort-core"]),
        (
            "service/Cargo.toml",
            &[
                "guvsort-proto",
                "guvsort-core",
                "guvsort-io",
                "guvsort-transport",
            ],
        ),
        (
            "bench/Cargo.toml",
            &[
                "guvsort-proto",
                "guvsort-core",
                "guvsort-io",
                "guvsort-transport",
                "guvsort-service",
            ],
        ),
        // The Python package builds on the library (the crates' facade, no transport).
        ("python/Cargo.toml", &["guvsort"]),
    ];
    for (manifest, allowed) in rules {
        let got = guvsort_crates(&normal_deps(manifest));
        let allowed_set = set(allowed);
        let extra: Vec<_> = got.difference(&allowed_set).collect();
        assert!(
            extra.is_empty(),
            "{manifest}: may use {allowed:?} of the guvsort crates, also uses {extra:?}"
        );
    }
}

/// core: the science without I/O, transports or command-line crates — proto and a
/// short list of small pure crates, nothing else.
#[test]
fn core_depends_on_proto_and_small_pure_crates_only() {
    let deps = normal_deps("core/Cargo.toml");
    let allowed = set(&[
        "guvsort-proto",
        "serde",
        "serde_json",
        "serde_path_to_error",
        "toml",
        "thiserror",
        "crossbeam-channel",
        "libc",
        "libm",
    ]);
    let extra: Vec<_> = deps.difference(&allowed).collect();
    assert!(
        extra.is_empty(),
        "guvsort-core must not depend on {extra:?} (only {allowed:?}): I/O, transports and the command line belong to other crates"
    );
    assert!(deps.contains("guvsort-proto"));
}

/// proto: the wire crate that acquisition software links alone — serde and,
/// optionally, iceoryx2 for its type names and serde_json for the layout as JSON.
#[test]
fn proto_depends_on_no_guvsort_crate() {
    let deps = normal_deps("proto/Cargo.toml");
    let allowed = set(&["serde", "iceoryx2", "serde_json"]);
    let extra: Vec<_> = deps.difference(&allowed).collect();
    assert!(
        extra.is_empty(),
        "guvsort-proto must not depend on {extra:?}"
    );
}

/// Only the transport crate knows iceoryx2 and zenoh (proto only iceoryx2's type-name
/// trait), and only io reads and writes HDF5.
#[test]
fn the_heavy_parts_each_in_one_crate() {
    for (dep, owners) in [
        ("zenoh", &["transport/Cargo.toml"][..]),
        ("iceoryx2", &["transport/Cargo.toml", "proto/Cargo.toml"]),
        ("rust-hdf5", &["io/Cargo.toml"]),
        ("axum", &["service/Cargo.toml"]),
        ("clap", &["Cargo.toml", "python/Cargo.toml"]),
    ] {
        for m in [
            "Cargo.toml",
            "proto/Cargo.toml",
            "core/Cargo.toml",
            "transport/Cargo.toml",
            "io/Cargo.toml",
            "service/Cargo.toml",
            "bench/Cargo.toml",
            "python/Cargo.toml",
        ] {
            assert_eq!(
                normal_deps(m).contains(dep),
                owners.contains(&m),
                "{m}: {dep} belongs to {owners:?} only"
            );
        }
    }
}

/// The command line is the binary's own: the library (src/lib.rs) does not declare it,
/// the binary (src/main.rs) does.
#[test]
fn the_command_line_is_private_to_the_binary() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let lib = std::fs::read_to_string(root.join("src/lib.rs")).unwrap();
    let main = std::fs::read_to_string(root.join("src/main.rs")).unwrap();
    assert!(
        !lib.lines()
            .any(|l| l.trim_start().starts_with("pub mod cli")
                || l.trim_start().starts_with("mod cli")),
        "src/lib.rs must not declare the cli module"
    );
    assert!(main.lines().any(|l| l.trim() == "mod cli;"));
}

/// core does no file I/O (ARCHITECTURE.md: files are guvsort-io's): no `std::fs` and no
/// `File` outside its test modules.
#[test]
fn core_does_no_file_io() {
    let mut files = Vec::new();
    crate::tidy::rust_files(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("core/src"),
        &mut files,
    );
    let mut found = Vec::new();
    for p in &files {
        let text = std::fs::read_to_string(p).unwrap();
        let body = text.split("#[cfg(test)]").next().unwrap_or("");
        for (i, line) in body.lines().enumerate() {
            let code = line.split("//").next().unwrap_or("");
            if code.contains("std::fs") || code.contains("File::") {
                found.push(format!("{}:{}: {}", p.display(), i + 1, line.trim()));
            }
        }
    }
    assert!(
        files.len() > 20,
        "only {} files under core/src",
        files.len()
    );
    assert!(found.is_empty(), "file I/O in core: {found:#?}");
}
