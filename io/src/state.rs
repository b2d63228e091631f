//! The sorter's state file (`serve --state`): a [`SorterState`] read and validated,
//! and written atomically (temp file, fsync, rename, fsync of the directory), so that
//! a crash at any point leaves the old file or the new one; temp files of an
//! interrupted write are removed at start. The format itself (JSON, versioned,
//! validated) is `guvsort_core::sorter::state`'s.

use guvsort_core::sorter::state::{SorterState, StateInvalid, StateParseError};
use std::io::Write;
use std::path::{Path, PathBuf};

/// A state file that cannot be read, parsed, used or written; names the file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum StateError {
    #[error("state file {}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("state file {}: {source}", path.display())]
    Parse {
        path: PathBuf,
        source: StateParseError,
    },
    #[error("state file {}: {source}", path.display())]
    Invalid { path: PathBuf, source: StateInvalid },
}

/// Reads and validates a state file.
///
/// # Errors
/// [`StateError`] naming the file, and the field where one is at fault.
pub fn read(path: &Path) -> Result<SorterState, StateError> {
    let text = std::fs::read_to_string(path).map_err(|source| StateError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    SorterState::from_json(&text).map_err(|source| StateError::Parse {
        path: path.to_path_buf(),
        source,
    })
}

/// Writes a state file atomically: `.<name>.tmp-<pid>` in the same directory, fsync,
/// rename over `path`, fsync of the directory. A crash at any point leaves the old file
/// or the new one.
///
/// # Errors
/// The state is invalid (nothing written) or an I/O step failed (the temp file is
/// removed).
pub fn write(path: &Path, state: &SorterState) -> Result<(), StateError> {
    let json = state.to_json().map_err(|source| StateError::Invalid {
        path: path.to_path_buf(),
        source,
    })?;
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "state".into());
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    let io = |p: &Path| {
        let p = p.to_path_buf();
        move |source| StateError::Io { path: p, source }
    };
    let result = (|| {
        let mut f = std::fs::File::create(&tmp).map_err(io(&tmp))?;
        f.write_all(json.as_bytes()).map_err(io(&tmp))?;
        f.write_all(b"\n").map_err(io(&tmp))?;
        f.sync_all().map_err(io(&tmp))?;
        drop(f);
        std::fs::rename(&tmp, path).map_err(io(path))?;
        // The rename itself is durable once the directory is synced.
        if let Ok(d) = std::fs::File::open(dir) {
            let _ = d.sync_all();
        }
        Ok(())
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Removes temp files `.<name>.tmp-<pid>` that a [`write()`] killed mid-way left next to
/// `path` (the state file itself is untouched); returns how many. Called at start.
pub fn remove_stale_temps(path: &Path) -> usize {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let Some(name) = path.file_name().map(|n| n.to_string_lossy().into_owned()) else {
        return 0;
    };
    let prefix = format!(".{name}.tmp-");
    let Ok(entries) = std::fs::read_dir(dir) else {
        return 0;
    };
    entries
        .filter_map(Result::ok)
        .filter(|e| {
            e.file_name()
                .to_string_lossy()
                .strip_prefix(&prefix)
                .is_some_and(|pid| !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit()))
        })
        .filter(|e| std::fs::remove_file(e.path()).is_ok())
        .count()
}

#[cfg(test)]
mod tests {
    use super::*;
    use guvsort_core::mixture::Gmm;
    use guvsort_core::sorter::{Sorter, SorterConfig};

    /// A state with a mixture: a sorter started from a prior.
    fn state() -> SorterState {
        let prior = Gmm::new(
            vec![0.1, 0.45, 0.45],
            vec![-3.0, -1.7, 0.9],
            vec![0.4, 0.3, 0.5],
        )
        .unwrap();
        let mut cfg = SorterConfig::default();
        cfg.mixture.components = guvsort_core::mixture::Components::Fixed(3);
        Sorter::new(cfg, Some(prior)).unwrap().snapshot()
    }

    #[test]
    fn written_atomically_read_back_and_stale_temps_removed() {
        let st = state();
        assert!(st.mixture.is_some());
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("rtdc1.state.json");
        write(&p, &st).unwrap();
        write(&p, &st).unwrap();
        assert_eq!(read(&p).unwrap(), st);
        let names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names.len(), 1, "no temp file left: {names:?}");
        // What a write killed before its rename leaves: removed at start, the rest kept.
        for n in [
            ".rtdc1.state.json.tmp-123",
            ".rtdc1.state.json.tmp-9",
            ".rtdc1.state.json.tmp-x",
            "other.json",
        ] {
            std::fs::write(dir.path().join(n), "{").unwrap();
        }
        assert_eq!(remove_stale_temps(&p), 2);
        let mut left: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        left.sort();
        assert_eq!(
            left,
            [".rtdc1.state.json.tmp-x", "other.json", "rtdc1.state.json"]
        );
        assert_eq!(read(&p).unwrap(), st);
    }

    #[test]
    fn errors_name_the_file_and_nothing_invalid_is_written() {
        let st = state();
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("s.json");
        let mut bad = st.clone();
        bad.mixture.as_mut().unwrap().components[1].m = f64::NAN;
        assert!(matches!(write(&p, &bad), Err(StateError::Invalid { .. })));
        assert!(!p.exists(), "nothing written");
        let json = st.to_json().unwrap();
        let v = st.mixture.as_ref().unwrap().components[1].m;
        let written = format!("\"m\": {}", serde_json::to_string(&v).unwrap());
        std::fs::write(&p, json.replacen(&written, "\"m\": null", 1)).unwrap();
        let e = read(&p).unwrap_err();
        assert!(matches!(e, StateError::Parse { .. }), "{e:?}");
        let e = e.to_string();
        assert!(e.contains(&p.display().to_string()), "names the file: {e}");
        assert!(
            e.contains("mixture.components[1].m"),
            "names the field: {e}"
        );
        assert!(matches!(
            read(&dir.path().join("missing.json")),
            Err(StateError::Io { .. })
        ));
    }
}
