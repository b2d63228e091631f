//! One file analysed as `guvsort analyze FILE` does it — loaded, its metadata
//! resolved with the flags, the batch method run, a failure mapped to its exit code —
//! for `analyze` on one file and for each file of a series ([`super::series`]).

use super::{exit, CliError, Progress};
use crate::analysis::{Analysis, AnalysisConfig, AnalysisError};
use crate::io::load::{FileAnalysis, FileError};
use crate::measurement::Measurement;
use crate::options::AnalyzeArgs;
use std::path::Path;

/// A `(done, total)` callback that shows "reading events" on stderr when `show` (and
/// stderr is a terminal and the file is long: [`Progress`]).
fn progress_bar(show: bool) -> impl FnMut(usize, usize) {
    let mut bar: Option<Progress> = None;
    move |done, total| {
        bar.get_or_insert_with(|| Progress::new("reading events", if show { total } else { 0 }))
            .tick(done);
    }
}

/// What analysing one file gave: the analysis, or the error with its exit code and,
/// when no event passed the filters, the partial analysis (measurement and per-event
/// rows, no populations).
pub struct FileOutcome {
    pub analysis: Option<Analysis>,
    /// The resolved measurement, when the metadata could be resolved.
    pub measurement: Option<Measurement>,
    pub error: Option<CliError>,
}

/// Loads and analyses one file with `cfg` and the metadata flags of `args`
/// ([`crate::io::load::analyze_file`]), the error mapped to its exit code.
pub fn analyze_file(
    path: &Path,
    args: &AnalyzeArgs,
    cfg: &AnalysisConfig,
    progress: bool,
) -> FileOutcome {
    let overrides = args.meta.overrides();
    let mut bar = progress_bar(progress);
    match crate::io::load::analyze_file(path, &overrides, cfg, &mut bar) {
        Ok(FileAnalysis {
            measurement,
            analysis,
        }) => FileOutcome {
            analysis: Some(analysis),
            measurement: Some(measurement),
            error: None,
        },
        Err(e) => {
            let msg = e.to_string();
            let (analysis, measurement, error) = match e {
                FileError::Analysis {
                    measurement,
                    source: AnalysisError::NoEvents { partial, .. },
                    ..
                } => (
                    Some(*partial),
                    Some(*measurement),
                    CliError {
                        code: exit::NO_EVENTS,
                        error: anyhow::anyhow!(msg),
                    },
                ),
                FileError::Analysis { measurement, .. } => (
                    None,
                    Some(*measurement),
                    CliError::from(anyhow::anyhow!(msg)),
                ),
                FileError::Io(e) => (None, None, CliError::bad_input(e)),
                FileError::Meta { .. } => (None, None, CliError::bad_input(anyhow::anyhow!(msg))),
                // (FileError is non_exhaustive: a new kind is a failure until mapped.)
                _ => (None, None, CliError::from(anyhow::anyhow!(msg))),
            };
            FileOutcome {
                analysis,
                measurement,
                error: Some(error),
            }
        }
    }
}
