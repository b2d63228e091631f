//! A prior model for the live sorter from a batch analysis: the `populations` of an
//! `analyze --json` file (weight, mean and sd of ln K per class) as a [`Gmm`], so that
//! `serve --prior` starts classifying at the first event instead of after a warm-up.

use guvsort_core::mixture::Gmm;
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// The part of `analyze --json` a prior needs.
#[derive(Debug, Deserialize)]
struct AnalysisJson {
    populations: Vec<PopulationJson>,
}

#[derive(Debug, Deserialize)]
struct PopulationJson {
    weight: f64,
    lnk_mean: f64,
    lnk_sd: f64,
}

/// A prior file could not be used; each variant names the file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PriorError {
    /// The operating system refused.
    #[error("{}: {source}", path.display())]
    Os {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// Not JSON, or a field of `analyze --json` missing or of the wrong type.
    #[error("{}: {field}: {message} (expected `guvsort analyze --json` output)", path.display())]
    Field {
        path: PathBuf,
        /// The field's path, e.g. `populations[1].lnk_sd` (`.` for the whole text).
        field: String,
        message: String,
    },
    /// The populations do not make a mixture (no population, a weight or sd ≤ 0, …).
    #[error("{}: {message}", path.display())]
    Model { path: PathBuf, message: String },
}

/// Reads the prior model of an `analyze --json` file.
///
/// # Errors
/// [`PriorError`], naming the file and, where one is at fault, the field.
pub fn load_prior(path: &Path) -> Result<Gmm, PriorError> {
    let text = std::fs::read_to_string(path).map_err(|source| PriorError::Os {
        path: path.to_path_buf(),
        source,
    })?;
    prior_from_json(&text, path)
}

/// [`load_prior`] on the text of the file at `path` (named in the errors).
fn prior_from_json(text: &str, path: &Path) -> Result<Gmm, PriorError> {
    let de = &mut serde_json::Deserializer::from_str(text);
    let a: AnalysisJson = serde_path_to_error::deserialize(de).map_err(|e| PriorError::Field {
        path: path.to_path_buf(),
        field: e.path().to_string(),
        message: e.into_inner().to_string(),
    })?;
    let (w, (m, s)): (Vec<f64>, (Vec<f64>, Vec<f64>)) = a
        .populations
        .iter()
        .map(|p| (p.weight, (p.lnk_mean, p.lnk_sd)))
        .unzip();
    Gmm::new(w, m, s).map_err(|e| PriorError::Model {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_the_populations_of_an_analysis() {
        let g = prior_from_json(
            r#"{"events": {"total": 3}, "populations": [
                {"weight": 0.25, "lnk_mean": -3.0, "lnk_sd": 0.5, "role": "outlier"},
                {"weight": 0.75, "lnk_mean": -1.5, "lnk_sd": 0.2}]}"#,
            Path::new("a.json"),
        )
        .unwrap();
        assert_eq!(g.means(), &[-3.0, -1.5]);
        assert_eq!(g.sds(), &[0.5, 0.2]);
        assert_eq!(g.weights(), &[0.25, 0.75]);
    }

    #[test]
    fn errors_name_the_file_and_field() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("prior.json");
        std::fs::write(
            &p,
            r#"{"populations": [{"weight": 1.0, "lnk_mean": -1.0, "lnk_sd": "x"}]}"#,
        )
        .unwrap();
        let e = load_prior(&p).unwrap_err().to_string();
        assert!(e.starts_with(&p.display().to_string()), "{e}");
        assert!(e.contains("populations[0].lnk_sd"), "{e}");
        std::fs::write(&p, r#"{"classes": []}"#).unwrap();
        let e = load_prior(&p).unwrap_err().to_string();
        assert!(e.contains("populations"), "{e}");
        std::fs::write(&p, r#"{"populations": []}"#).unwrap();
        assert!(matches!(load_prior(&p), Err(PriorError::Model { .. })));
        assert!(matches!(
            load_prior(&d.path().join("missing.json")),
            Err(PriorError::Os { .. })
        ));
    }
}
