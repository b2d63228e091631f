//! Tidiness that the compiler does not check: every Rust source file of the library
//! crates opens with a module doc comment (`//!`) saying what it is for (issue 12).

use std::path::{Path, PathBuf};

/// Every `.rs` file under `dir`, recursively, into `out`.
pub(crate) fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let entries = std::fs::read_dir(dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
    for e in entries {
        let p = e.unwrap().path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

#[test]
fn every_module_has_a_doc_comment() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files = Vec::new();
    for d in [
        "src",
        "proto/src",
        "core/src",
        "io/src",
        "transport/src",
        "service/src",
        "bench/src",
        "python/src",
    ] {
        rust_files(&root.join(d), &mut files);
    }
    assert!(
        files.len() > 50,
        "only {} files found under {}",
        files.len(),
        root.display()
    );
    let missing: Vec<_> = files
        .iter()
        .filter(|p| {
            let text = std::fs::read_to_string(p).unwrap();
            !text.trim_start().starts_with("//!")
        })
        .map(|p| p.strip_prefix(root).unwrap().display().to_string())
        .collect();
    assert!(
        missing.is_empty(),
        "files without a module doc comment (`//!` first): {missing:?}"
    );
}
