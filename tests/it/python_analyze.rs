//! The Python package (`python/`, `import guvsort`) gives what the command gives.
//!
//! Why: `guvsort.analyze(path, **options)` is meant to be `guvsort analyze path
//! --flags --json` as a dict, and its errors the command's. This test installs the
//! package from the repository into the venv of `GUVSORT_PYTHON` the way a user does,
//! `pip install ./python` (offline: `--no-index --no-build-isolation`, so maturin
//! comes from the venv; `.ci/run` installs it), then runs `python/tests/
//! test_analyze.py` against this build's `guvsort` binary: every real file in
//! `../shared/data/rtdc` (full and partial analyses, metadata errors), a simulated
//! series (`guvsort simulate`) with several option sets, the per-event arrays against
//! `--events`, broken files, bad keywords and values, and `guvsort.features` against
//! dclab's stored features.
//!
//! The wheel is built in this build's target directory and profile (dev in CI), so
//! it reuses the compiled dependencies; the test prints how long building and
//! testing took. Without `GUVSORT_PYTHON` it prints `SKIPPED: GUVSORT_PYTHON not set`
//! and passes; CI always sets it.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

#[test]
fn python_package_equals_the_command() {
    let Some(python) = std::env::var_os("GUVSORT_PYTHON") else {
        println!("SKIPPED: GUVSORT_PYTHON not set");
        return;
    };
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let bin = Path::new(env!("CARGO_BIN_EXE_guvsort"));
    // target/<profile dir>/guvsort: the wheel is built beside it.
    let profile_dir = bin.parent().expect("the binary is in a profile directory");
    let target_dir = profile_dir.parent().expect("in a target directory");
    let profile = match profile_dir.file_name().and_then(|n| n.to_str()) {
        Some("debug") => "dev",
        Some(other) => other,
        None => panic!("no profile directory in {}", bin.display()),
    };

    // maturin's build hook runs `maturin` from PATH: the venv's scripts directory,
    // which is on PATH only in an activated venv.
    let out = Command::new(&python)
        .args([
            "-c",
            "import sysconfig; print(sysconfig.get_path('scripts'))",
        ])
        .output()
        .unwrap_or_else(|e| panic!("cannot run GUVSORT_PYTHON={python:?}: {e}"));
    assert!(out.status.success(), "{out:?}");
    let scripts = String::from_utf8(out.stdout).unwrap().trim().to_string();
    let path = std::env::join_paths(std::iter::once(PathBuf::from(&scripts)).chain(
        std::env::split_paths(&std::env::var_os("PATH").unwrap_or_default()),
    ))
    .unwrap();

    let t0 = Instant::now();
    let out = Command::new(&python)
        .args([
            "-m",
            "pip",
            "install",
            "--quiet",
            "--disable-pip-version-check",
            "--no-index",
            "--no-build-isolation",
            "--no-deps",
            "--force-reinstall",
        ])
        .arg(root.join("python"))
        .env("PATH", path)
        .env("CARGO_TARGET_DIR", target_dir)
        // Stripped and stored uncompressed: a debug build's wheel is written and
        // unpacked once; deflating its 40 MB took 3 s.
        .env(
            "MATURIN_PEP517_ARGS",
            format!("--profile {profile} --strip --compression-method stored"),
        )
        .output()
        .unwrap_or_else(|e| panic!("cannot run GUVSORT_PYTHON={python:?}: {e}"));
    assert!(
        out.status.success(),
        "pip install ./python failed ({}; needs maturin in the venv, {scripts}):\n{}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let built = t0.elapsed();

    let t1 = Instant::now();
    let cwd = tempfile::tempdir().unwrap();
    let out = Command::new(&python)
        .args(["-m", "pytest", "-q", "-p", "no:cacheprovider"])
        .arg(root.join("python/tests/test_analyze.py"))
        // Outside the source tree, so that `import guvsort` is the installed package.
        .current_dir(cwd.path())
        .env("GUVSORT_BIN", bin)
        .env("GUVSORT_RTDC_DIR", root.join("../shared/data/rtdc"))
        .env("PYTHONDONTWRITEBYTECODE", "1")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    println!("{stdout}");
    println!(
        "pip install ./python ({profile} profile): {:.1} s; tests: {:.1} s",
        built.as_secs_f64(),
        t1.elapsed().as_secs_f64()
    );
    assert!(
        out.status.success(),
        "python/tests/test_analyze.py failed ({}):\n{stdout}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains(" passed"), "pytest ran no tests:\n{stdout}");
    assert!(
        !stdout.contains("skipped"),
        "no test may be skipped:\n{stdout}"
    );
}
