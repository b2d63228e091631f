//! One measurement file → the batch method's input, and the batch method on a file.
//!
//! [`load`] reads a `.rtdc` (contours, or contours traced from the stored masks) or a
//! dclab TSV/CSV export into per-event measured values; [`analyze_file`] adds the
//! metadata ([`Measurement::resolve`]) and runs [`analysis::analyze`]. They are what
//! `guvsort analyze FILE` does before it prints anything, and what the Python
//! bindings (`python/`) call, so the command and `guvsort.analyze` cannot drift apart:
//! the analysis JSON of both is the [`Analysis`]'s `Serialize`.
//!
//! Errors are typed and name the file: [`IoError`] for the file itself (with the
//! dataset, attribute, line or column), [`FileError`] for the steps after it.

use super::rtdc::{ContourSource, RtdcFile};
use super::{tsv, IoError};
use guvsort_core::analysis::{self, Analysis, AnalysisConfig, AnalysisError, Measured};
use guvsort_core::features::{ContourError, FeatureExtractor};
use guvsort_core::geometry::Point;
use guvsort_core::measurement::{Measurement, MetaError, Overrides, RawMeta};
use std::path::{Path, PathBuf};

/// A measurement loaded from a file: metadata and per-event measured values.
pub struct Loaded {
    pub meta: RawMeta,
    /// Event i's measured values, or why its contour gives none.
    pub events: Vec<Result<Measured, ContourError>>,
    /// Where the features come from.
    pub features: FeatureSource,
}

/// Where [`load`] took the events' features from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FeatureSource {
    /// Computed from the stored contours (`events/contour`).
    Contours,
    /// Computed from the contours traced from the stored masks (`events/mask`).
    Masks,
    /// An .rtdc file with neither: its stored `area_um`, `deform` (and `area_ratio`,
    /// … where present), used as they are.
    Stored,
    /// A dclab TSV/CSV export's columns, used as they are.
    Table,
}

/// A dclab-style text export rather than an HDF5 file: by extension, `.tsv`, `.csv`,
/// `.txt` or `.tab` (any case).
pub fn is_table(path: &Path) -> bool {
    matches!(
        path.extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .as_deref(),
        Some("tsv" | "csv" | "txt" | "tab")
    )
}

/// Loads `path` (.rtdc via contours or traced masks, or its stored features when it
/// has neither; TSV/CSV via its columns). Features of contours are computed at
/// `pixel_size_um` when given, else at the file's pixel size. Contours are decoded
/// (masks traced) and their features computed on `threads` threads
/// ([`RtdcFile::map_contours`]; [`decode_threads_within`] gives a share of the cores),
/// with the same result as one. `progress(done, total)` runs as
/// events of an .rtdc file are done (a table is read at once and does not call it).
///
/// # Errors
/// An [`IoError`] naming the file and the dataset, attribute, line or column that is
/// wrong (missing, not HDF5, truncated, no contours, …).
pub fn load(
    path: &Path,
    pixel_size_um: Option<f64>,
    threads: usize,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Loaded, IoError> {
    if is_table(path) {
        let t = tsv::read_table(path)?;
        let col = |n: &str| t.column(n);
        let events = from_columns(
            col("area_um").unwrap_or_default(),
            col("deform").unwrap_or_default(),
            [
                col("area_ratio"),
                col("area_msd"),
                col("pos_x"),
                col("size_x"),
            ],
        );
        return Ok(Loaded {
            meta: t.meta.clone(),
            events,
            features: FeatureSource::Table,
        });
    }
    let mut f = RtdcFile::open(path)?;
    let meta = f.meta().clone();
    if f.source() == ContourSource::None {
        return stored_features(&f, meta);
    }
    let px = pixel_size_um.or(meta.pixel_size_um);
    // Without a pixel size the features cannot be computed; Measurement::resolve
    // reports that (with the flag to give it) before anything is used.
    let events = f.map_contours(
        threads.max(1),
        progress,
        FeatureExtractor::new,
        |fx, contour: &[Point]| {
            fx.compute(contour, px.unwrap_or(f64::NAN))
                .map(|ft| Measured::from(&ft))
        },
    )?;
    let features = match f.source() {
        ContourSource::Masks { .. } => FeatureSource::Masks,
        _ => FeatureSource::Contours,
    };
    Ok(Loaded {
        meta,
        events,
        features,
    })
}

/// Per-event measured values from feature columns (a table's, or an .rtdc file's
/// stored features): `area_um` and `deform` (of equal length), and optional
/// `area_ratio`, `area_msd`, `pos_x`, `size_x`.
fn from_columns(
    area: &[f64],
    deform: &[f64],
    [ratio, msd, posx, sizex]: [Option<&[f64]>; 4],
) -> Vec<Result<Measured, ContourError>> {
    (0..area.len())
        .map(|i| {
            Ok(Measured {
                area_um: area[i],
                deform: deform[i],
                area_ratio: ratio.map(|c| c[i]),
                area_msd: msd.map(|c| c[i]),
                pos_x: posx.map(|c| c[i]),
                size_x: sizex.map(|c| c[i]),
            })
        })
        .collect()
}

/// The measured values of an .rtdc file that stores no contours or masks (a dclab or
/// dcnum export of features only): its stored `area_um` and `deform`, as a table's.
fn stored_features(f: &RtdcFile, meta: RawMeta) -> Result<Loaded, IoError> {
    let required = |name: &str| {
        f.feature(name)?.ok_or_else(|| IoError::Dataset {
            path: f.path().to_path_buf(),
            dataset: format!("events/{name}"),
            what: format!(
                "missing: the file stores no contours (events/contour) or masks \
                 (events/mask) to compute the features from, and no stored {name} to \
                 use instead"
            ),
        })
    };
    let (area, deform) = (required("area_um")?, required("deform")?);
    let [ratio, msd, posx, sizex] =
        ["area_ratio", "area_msd", "pos_x", "size_x"].map(|n| f.feature(n));
    let optional = [ratio?, msd?, posx?, sizex?];
    let events = from_columns(&area, &deform, optional.each_ref().map(|c| c.as_deref()));
    Ok(Loaded {
        meta,
        events,
        features: FeatureSource::Stored,
    })
}

/// Threads to decode and compute features on within a share of `cores` (at least 1,
/// at most 8): what one of several files analysed at once may use, so that `analyze
/// --jobs N` does not start N × cores threads. `GUVSORT_DECODE_THREADS` overrides it
/// (1 reads serially).
pub fn decode_threads_within(cores: usize) -> usize {
    std::env::var("GUVSORT_DECODE_THREADS")
        .ok()
        .and_then(|v| v.trim().parse::<usize>().ok())
        .filter(|&n| n > 0)
        .unwrap_or(cores.clamp(1, 8))
}

/// The batch method's result on one file.
#[derive(Debug, Clone)]
pub struct FileAnalysis {
    /// The resolved metadata the analysis used.
    pub measurement: Measurement,
    pub analysis: Analysis,
}

/// Why [`analyze_file`] gave no analysis. Every message starts with the file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FileError {
    /// The file cannot be read (its message names the file and what is wrong).
    #[error(transparent)]
    Io(#[from] IoError),
    /// A metadata item is missing or invalid: the message names the file attribute
    /// and the flag that gives it.
    #[error("{}: {source}", path.display())]
    Meta {
        path: PathBuf,
        #[source]
        source: MetaError,
    },
    /// The batch method failed; [`AnalysisError::NoEvents`] holds the partial analysis
    /// (per-event values and reject reasons, no populations).
    #[error("{}: {source}", path.display())]
    Analysis {
        path: PathBuf,
        /// The metadata were resolved before the analysis failed (boxed: the error
        /// stays small on the success path).
        measurement: Box<Measurement>,
        #[source]
        source: AnalysisError,
    },
}

/// Loads `path` ([`load`], features at `overrides.pixel_size_um` when given, decoded on
/// [`decode_threads_within`] `cfg.threads`), resolves its metadata with `overrides`
/// and runs the batch method with `cfg`: what `guvsort analyze FILE` computes.
///
/// The analysis' warnings (also a partial analysis') say so when the features are
/// the file's stored ones ([`FeatureSource::Stored`]), and when a pixel size given in
/// `overrides` differs from the file's while stored features or a table's are used
/// (their `area_um` was computed at the file's pixel size and is used as it is).
///
/// # Errors
/// [`FileError`]: the file (exit code 3 in the command), the metadata (3), no event
/// passing the filters (4, with the partial analysis), the mixture fit (1).
pub fn analyze_file(
    path: &Path,
    overrides: &Overrides,
    cfg: &AnalysisConfig,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<FileAnalysis, FileError> {
    let loaded = load(
        path,
        overrides.pixel_size_um,
        decode_threads_within(cfg.threads),
        progress,
    )?;
    let measurement =
        Measurement::resolve(&loaded.meta, overrides).map_err(|source| FileError::Meta {
            path: path.to_path_buf(),
            source,
        })?;
    let notes = feature_notes(&loaded, overrides.pixel_size_um);
    let with_notes = |a: &mut Analysis| {
        a.warnings.splice(0..0, notes.iter().cloned());
    };
    match analysis::analyze(&loaded.events, &measurement, cfg) {
        Ok(mut analysis) => {
            with_notes(&mut analysis);
            Ok(FileAnalysis {
                measurement,
                analysis,
            })
        }
        Err(mut source) => {
            if let AnalysisError::NoEvents { partial, .. } = &mut source {
                with_notes(partial);
            }
            Err(FileError::Analysis {
                path: path.to_path_buf(),
                measurement: Box::new(measurement),
                source,
            })
        }
    }
}

/// The warnings [`analyze_file`] puts first: features used as stored, and a pixel
/// size given that does not match the one their `area_um` was computed at.
fn feature_notes(loaded: &Loaded, pixel_size_um: Option<f64>) -> Vec<String> {
    let mut notes = Vec::new();
    if loaded.features == FeatureSource::Stored {
        notes.push(
            "the file stores no contours or masks: its stored area_um and deform are used \
             as they are (features not computed by guvsort)"
                .to_string(),
        );
    }
    let stored = matches!(
        loaded.features,
        FeatureSource::Stored | FeatureSource::Table
    );
    if let (true, Some(given), Some(file)) = (stored, pixel_size_um, loaded.meta.pixel_size_um) {
        if given != file {
            notes.push(format!(
                "pixel size {given} µm given, the file's is {file} µm: the stored area_um \
                 (computed at the file's pixel size) is used as it is; the pixel size given \
                 sets the pixelation correction only"
            ));
        }
    }
    notes
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A file's decode threads are its share of the cores, at least 1 and at most 8
    /// (what `analyze --jobs N` gives each file); the environment variable wins.
    #[test]
    fn decode_threads_are_the_share_of_the_cores() {
        match std::env::var("GUVSORT_DECODE_THREADS") {
            Err(_) => {
                assert_eq!(decode_threads_within(0), 1);
                assert_eq!(decode_threads_within(3), 3);
                assert_eq!(decode_threads_within(64), 8);
            }
            Ok(v) => {
                let n: usize = v.trim().parse().unwrap_or(0);
                if n > 0 {
                    assert_eq!(decode_threads_within(64), n);
                }
            }
        }
    }

    #[test]
    fn errors_name_the_file() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("garbage.rtdc");
        std::fs::write(&p, b"not an hdf5 file at all").unwrap();
        let mut calls = 0;
        let e = analyze_file(
            &p,
            &Overrides::default(),
            &AnalysisConfig::default(),
            &mut |_, _| calls += 1,
        )
        .unwrap_err();
        assert!(matches!(e, FileError::Io(IoError::Hdf5 { .. })), "{e:?}");
        assert!(e.to_string().starts_with(&p.display().to_string()), "{e}");
        assert_eq!(calls, 0);
    }

    #[test]
    fn a_table_without_metadata_names_the_attribute_and_flag() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("m.tsv");
        std::fs::write(&p, "area_um\tdeform\n100\t0.01\n").unwrap();
        let e = analyze_file(
            &p,
            &Overrides::default(),
            &AnalysisConfig::default(),
            &mut |_, _| {},
        )
        .unwrap_err();
        let FileError::Meta { path, source } = &e else {
            panic!("{e:?}")
        };
        assert_eq!(path, &p);
        assert!(matches!(source, MetaError::Missing { .. }), "{source:?}");
        let s = e.to_string();
        assert!(s.starts_with(&format!("{}: missing", p.display())), "{s}");
        assert!(s.contains("--pixel-size"), "{s}");
    }
}
