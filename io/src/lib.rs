//! guvsort's files: reading measurements (`.rtdc`, HDF5 as Shape-In and dclab write
//! it, and dclab-style TSV/CSV feature tables; [`load`] turns either into the batch
//! method's input and runs it on a file), writing them ([`rtdc_write`], crash-safe
//! live recording in [`record`], synthetic scenes in [`simulate`]) and what a batch
//! analysis writes: per-event tables and exports ([`export`]), series summaries
//! ([`series`]) and SVG figures ([`plot`]).
//!
//! Depends on `guvsort-core` and `guvsort-proto` only: never on a transport or the
//! serve loop (checked by `tests/it/crate_boundaries.rs`).
//!
//! Offline analysis and the tests start from files recorded by the acquisition
//! software; this module turns them into the types the pure core uses: contours
//! ([`guvsort_core::geometry::Point`]), feature columns (`f64`) and metadata
//! ([`guvsort_core::measurement::RawMeta`]).
//!
//! Every failure is an [`IoError`] whose message names the file, the dataset or
//! attribute (or line and column) and what was wrong. A broken, truncated or
//! non-HDF5 file gives an error, never a panic: calls into `rust-hdf5` are wrapped in
//! `catch_unwind` so a panic inside the crate on a malformed file also becomes an
//! [`IoError::Hdf5`].

pub mod chunk;
pub mod config;
pub mod export;
pub mod load;
pub mod plot;
pub mod prior;
pub mod record;
pub mod rtdc;
pub mod rtdc_write;
pub mod series;
pub mod simulate;
pub mod state;
pub mod tsv;

pub use rtdc::{AttrValue, ContourSource, RtdcFile};
pub use tsv::{read_table, Table};

use std::path::PathBuf;

/// A file could not be read, or holds something other than what was expected.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum IoError {
    /// The operating system refused (missing file, permissions, …).
    #[error("{}: {source}", path.display())]
    Os {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The file is not a readable HDF5 file (not HDF5, truncated, corrupt).
    #[error("{}: cannot read as HDF5 (.rtdc): {what}", path.display())]
    Hdf5 { path: PathBuf, what: String },
    /// A dataset is missing, unreadable, or has the wrong shape or type.
    #[error("{}: dataset {dataset}: {what}", path.display())]
    Dataset {
        path: PathBuf,
        dataset: String,
        what: String,
    },
    /// A root attribute is unreadable or has the wrong type or value.
    #[error("{}: attribute {attribute:?}: {what}", path.display())]
    Attribute {
        path: PathBuf,
        attribute: String,
        what: String,
    },
    /// An event index past the end.
    #[error("{}: event {index} requested, the file has {len} events", path.display())]
    EventIndex {
        path: PathBuf,
        index: usize,
        len: usize,
    },
    /// The file has neither `events/contour` nor `events/mask`.
    #[error("{}: no contours: the file has neither events/contour nor events/mask", path.display())]
    NoContours { path: PathBuf },
    /// A text table with a malformed line or value (`line` 0: the whole file, not one
    /// line: not text, no header).
    #[error("{}: {}{what}", path.display(), table_place(*line, column.as_deref()))]
    Table {
        path: PathBuf,
        line: usize,
        column: Option<String>,
        what: String,
    },
    /// A text table lacks a required column.
    #[error("{}: missing required column {column:?} (found: {found})", path.display())]
    MissingColumn {
        path: PathBuf,
        column: String,
        found: String,
    },
}

/// `line N, column "C": ` of a [`IoError::Table`], or nothing for the whole file.
fn table_place(line: usize, column: Option<&str>) -> String {
    match (line, column) {
        (0, _) => String::new(),
        (l, None) => format!("line {l}: "),
        (l, Some(c)) => format!("line {l}, column {c:?}: "),
    }
}
