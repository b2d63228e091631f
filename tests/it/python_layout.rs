//! The Python client's ctypes mirrors have the Rust byte layout.
//!
//! Why: iceoryx2 matches payloads by type name, size and alignment only, so a Python
//! mirror with shuffled fields would connect and misread silently. This test writes
//! `guvsort_proto::layout::layout_json()` (computed from the Rust definitions) to a temp
//! file and runs the client's pytest suite against it (`GUVSORT_LAYOUT_JSON`), with the
//! Python interpreter named by `GUVSORT_PYTHON` (CI points it at a venv with numpy,
//! pytest, iceoryx2, eclipse-zenoh, h5py). The suite compares every size, alignment,
//! type name, field offset/size/element type, enum code, flag bit and constant
//! (`clients/python/tests/test_layout.py`) and exercises building/decoding/refusals on
//! real bytes (`test_wire.py`).
//!
//! Without `GUVSORT_PYTHON` the test prints `SKIPPED: GUVSORT_PYTHON not set` and passes;
//! CI always sets it.

use std::path::Path;
use std::process::Command;

#[test]
fn python_mirrors_match_layout_json() {
    let Some(python) = std::env::var_os("GUVSORT_PYTHON") else {
        println!("SKIPPED: GUVSORT_PYTHON not set");
        return;
    };
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let client = root.join("clients/python");
    let dir = tempfile::tempdir().unwrap();
    let json_path = dir.path().join("layout.json");
    std::fs::write(
        &json_path,
        serde_json::to_vec_pretty(&guvsort_proto::layout::layout_json()).unwrap(),
    )
    .unwrap();

    let out = Command::new(&python)
        .args([
            "-m",
            "pytest",
            "-q",
            "-p",
            "no:cacheprovider",
            "tests/test_layout.py",
            "tests/test_wire.py",
            "tests/test_gate.py",
        ])
        .current_dir(&client)
        .env("GUVSORT_LAYOUT_JSON", &json_path)
        // The package is importable from the source tree whether or not the venv has it
        // installed with `pip install -e clients/python`.
        .env("PYTHONPATH", &client)
        .env("PYTHONDONTWRITEBYTECODE", "1")
        .output()
        .unwrap_or_else(|e| panic!("cannot run GUVSORT_PYTHON={python:?}: {e}"));
    let stdout = String::from_utf8_lossy(&out.stdout);
    println!("{stdout}");
    assert!(
        out.status.success(),
        "pytest failed ({}):\n{stdout}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    // A suite that collected nothing would also exit 0 with some plugins; insist on passes.
    assert!(stdout.contains(" passed"), "pytest ran no tests:\n{stdout}");
    assert!(
        !stdout.contains("skipped"),
        "layout tests must not skip:\n{stdout}"
    );
}
