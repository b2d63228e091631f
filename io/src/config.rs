//! Scene config files: a TOML file read and parsed into a [`SorterConfig`] (the keys,
//! their defaults and checks are `guvsort_core::sorter::config`'s; errors name the
//! file and the key).

use guvsort_core::sorter::config::{ConfigError, SorterConfig};
use std::path::Path;

/// Reads and parses a scene config file.
///
/// # Errors
/// As [`SorterConfig::from_toml`], or [`ConfigError::Read`] when the file cannot be
/// read.
pub fn load_config(path: &Path) -> Result<SorterConfig, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
        path: path.to_owned(),
        source,
    })?;
    SorterConfig::from_toml(&text, &path.display().to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_a_file_and_names_it_in_errors() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("scene.toml");
        std::fs::write(&p, "instrument = \"rtdc7\"\n").unwrap();
        assert_eq!(load_config(&p).unwrap().instrument, "rtdc7");
        std::fs::write(&p, "instrument = 7\n").unwrap();
        let e = load_config(&p).unwrap_err().to_string();
        assert!(e.contains("scene.toml") && e.contains("instrument"), "{e}");
        let missing = d.path().join("missing.toml");
        assert!(matches!(
            load_config(&missing),
            Err(ConfigError::Read { .. })
        ));
    }
}
