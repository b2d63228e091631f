//! Writing `.rtdc` (RT-DC HDF5) files that dclab opens and its integrity checker
//! accepts, with `rust-hdf5` (pure Rust, no libhdf5).
//!
//! Why: synthetic measurements ([`crate::simulate`]) and, later, guvsort's own
//! recordings must be readable by the lab's existing tools (dclab, Shape-Out), so the
//! layout follows what dclab's own `RTDCWriter` produces (checked against dclab 0.73.4):
//!
//! | object | layout |
//! |---|---|
//! | root attributes `section:key` | scalar strings (variable-length UTF-8), `int64`, `float64`; every name has exactly one `:` (dclab splits on it) |
//! | `events/contour/<i>` | `N × 2` `int32`, columns (x, y) in pixels, one dataset per event, `i` from 0; in Shape-In's orientation (negative shoelace sign in x, y, as [`guvsort_core::trace`] gives): dclab's `volume` comes out negative for the reverse order |
//! | `events/<feature>` | 1-D `float64`: `area_um`, `deform`, `area_msd`, `area_cvx`, `area_ratio`, `pos_x`, `pos_y`, `size_x`, `size_y`, `index` (1-based, as the checker demands), `frame`, `time` (s) |
//! | `events/userdef<k>` | 1-D `float64`, per-event extra values (ground truth of synthetic files) |
//! | `events/mask` | optional `N × H × W` `uint8` 0/255 with fixed-length ASCII attributes `CLASS = IMAGE`, `IMAGE_SUBCLASS = IMAGE_GRAYSCALE`, `IMAGE_VERSION = 1.2` |
//! | `logs/<name>` | 1-D fixed-length byte strings (`S100`, longer if a line is), as `RTDCWriter.write_text` |
//!
//! Every dataset is chunked and compressed (Zstd level 5 — what dclab calls "properly
//! compressed" — or gzip, or none) with the Fletcher-32 checksum, like dclab's files.
//!
//! **Extra features.** dclab silently drops feature names it does not know when it
//! opens a file, and its integrity checker reports each one as a *violation*
//! ("Features: Unknown key"). Per-event extras therefore go to dclab's user-defined
//! features `userdef0` … `userdef9`. Their meaning is recorded twice: as root attributes
//! `user:userdef<k>` (dclab's free-form `user` configuration section, shown by
//! `ds.config["user"]`) and in the log `logs/guvsort-userdef` (one `userdef<k>: text`
//! line each).
//!
//! **Incremental writing.** Events go to disk as they are pushed: scalar features and
//! masks are appended to chunked, unlimited datasets (only the unfinished chunk is held
//! in memory), each contour is its own dataset. [`RtdcWriter::finish`] writes the
//! event count (`experiment:event count`), flushes the chunk buffers and closes the
//! file. A writer dropped or crashed before `finish` leaves a file without event count
//! whose HDF5 index structures may be incomplete: it is not guaranteed to open
//! (rust-hdf5's `H5File::flush` hands bytes to the OS but leaves object headers and the
//! superblock to `close`). Crash-safe recording is [`crate::record`]: it rotates into
//! closed segment files (rust-hdf5's SWMR writer cannot commit the per-event contour
//! datasets dclab needs before `close`; see there).

use guvsort_core::features::Features;
use guvsort_core::geometry::Point;
use rust_hdf5::format::messages::filter::{FILTER_FLETCHER32, FLAG_MANDATORY};
use rust_hdf5::{DatatypeMessage, Filter, FilterPipeline, H5Dataset, H5File};
use std::path::{Path, PathBuf};

/// Compression of every dataset.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Compression {
    /// No compression filter (Fletcher-32 still applied).
    None,
    /// Deflate at the given level (1–9).
    Gzip(u32),
    /// Zstandard (HDF5 filter 32015) at the given level; dclab uses 5.
    Zstd(u32),
}

/// One log: a name under `logs/` and its lines.
#[derive(Debug, Clone, PartialEq)]
pub struct Log {
    pub name: String,
    pub lines: Vec<String>,
}

/// Everything the writer stores once per file: the root attributes dclab's integrity
/// checker expects, the meaning of the extra (`userdef`) features, logs, options.
#[derive(Debug, Clone, PartialEq)]
pub struct WriteMeta {
    /// `experiment:sample`.
    pub sample: String,
    /// `experiment:run index`.
    pub run_index: i64,
    /// `experiment:date`, `YYYY-MM-DD`.
    pub date: String,
    /// `experiment:time`, `HH:MM:SS`.
    pub time: String,
    /// `imaging:pixel size`, µm/pixel.
    pub pixel_size_um: f64,
    /// `imaging:frame rate`, Hz.
    pub frame_rate_hz: f64,
    /// `imaging:roi size x` / `y`, pixels (also the mask shape W × H).
    pub roi_size_x: u32,
    pub roi_size_y: u32,
    /// `imaging:roi position x` / `y`, pixels.
    pub roi_position_x: i64,
    pub roi_position_y: i64,
    /// `imaging:flash device`.
    pub flash_device: String,
    /// `imaging:flash duration`, µs.
    pub flash_duration_us: f64,
    /// `setup:identifier`.
    pub identifier: String,
    /// `setup:channel width`, µm.
    pub channel_width_um: f64,
    /// `setup:chip region`: "channel" or "reservoir".
    pub chip_region: String,
    /// `setup:flow rate` (total), `setup:flow rate sample`, `setup:flow rate sheath`,
    /// µL/s. dclab checks that sample + sheath = total.
    pub flow_rate_ul_s: f64,
    pub flow_rate_sample_ul_s: f64,
    pub flow_rate_sheath_ul_s: f64,
    /// `setup:medium`, e.g. "CellCarrierB".
    pub medium: String,
    /// `setup:module composition`.
    pub module_composition: String,
    /// `setup:software version`.
    pub software_version: String,
    /// `setup:temperature`, °C.
    pub temperature_c: f64,
    /// Meaning of the per-event extras, in order: extra `k` is stored as `userdef<k>`.
    /// At most 10.
    pub userdef: Vec<String>,
    /// Free-form `user:<key>` root attributes (dclab's `user` section).
    pub user: Vec<(String, String)>,
    /// Logs under `logs/`.
    pub logs: Vec<Log>,
    /// Store `events/mask` (then every event needs a mask, see
    /// [`RtdcWriter::push_event_with_mask`]).
    pub masks: bool,
    pub compression: Compression,
}

impl WriteMeta {
    /// Metadata of a channel measurement with the common defaults of an AcCellerator
    /// setup: ROI 250 × 80 px at position 0, frame rate 2000 Hz, LED flash of 2 µs,
    /// sample flow a quarter of the total, Zstd 5, no masks, no extras.
    pub fn channel(
        sample: &str,
        pixel_size_um: f64,
        channel_width_um: f64,
        flow_rate_ul_s: f64,
        medium: &str,
        temperature_c: f64,
    ) -> WriteMeta {
        WriteMeta {
            sample: sample.to_string(),
            run_index: 1,
            date: "2026-01-01".into(),
            time: "00:00:00".into(),
            pixel_size_um,
            frame_rate_hz: 2000.0,
            roi_size_x: 250,
            roi_size_y: 80,
            roi_position_x: 0,
            roi_position_y: 0,
            flash_device: "LED".into(),
            flash_duration_us: 2.0,
            identifier: format!("guvsort-{sample}"),
            channel_width_um,
            chip_region: "channel".into(),
            flow_rate_ul_s,
            flow_rate_sample_ul_s: flow_rate_ul_s * 0.25,
            flow_rate_sheath_ul_s: flow_rate_ul_s * 0.75,
            medium: medium.to_string(),
            module_composition: "AcCellerator".into(),
            software_version: format!("guvsort {}", env!("CARGO_PKG_VERSION")),
            temperature_c,
            userdef: Vec::new(),
            user: Vec::new(),
            logs: Vec::new(),
            masks: false,
            compression: Compression::Zstd(5),
        }
    }
}

/// Per-event scalar features as stored (the writer adds `index`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EventFeatures {
    /// Shape features of the contour (Shape-In convention, uncorrected).
    pub shape: Features,
    /// Camera frame number.
    pub frame: u64,
    /// Time since the start of the measurement, s.
    pub time_s: f64,
}

/// A write that failed. Every variant names the file; HDF5 errors name the dataset or
/// attribute too.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum WriteError {
    #[error("{}: `{object}`: {source}", file.display())]
    Hdf5 {
        file: PathBuf,
        object: String,
        /// Boxed: `Hdf5Error` is large, and every write returns this `Result`.
        #[source]
        source: Box<rust_hdf5::Hdf5Error>,
    },
    #[error("{}: {why}", file.display())]
    Invalid { file: PathBuf, why: String },
    /// The file could not be created (its directory is missing, not writable, …).
    #[error("{}: cannot create the file{}: {source}", file.display(), missing_dir(file))]
    Create {
        file: PathBuf,
        #[source]
        source: Box<rust_hdf5::Hdf5Error>,
    },
}

/// ` (directory D does not exist)` when `file`'s directory is missing, else nothing.
fn missing_dir(file: &Path) -> String {
    match file.parent() {
        Some(d) if !d.as_os_str().is_empty() && !d.exists() => {
            format!(" (directory {} does not exist)", d.display())
        }
        _ => String::new(),
    }
}

const SCALAR_FEATURES: [&str; 12] = [
    "area_um",
    "deform",
    "area_msd",
    "area_cvx",
    "area_ratio",
    "pos_x",
    "pos_y",
    "size_x",
    "size_y",
    "index",
    "frame",
    "time",
];
const CHUNK_EVENTS: usize = 1024;
const MASK_CHUNK_EVENTS: usize = 16;
const LOG_MIN_WIDTH: usize = 100;

/// Writes one `.rtdc` file event by event. See the module docs for the layout.
pub struct RtdcWriter {
    path: PathBuf,
    file: Option<H5File>,
    scalars: Vec<H5Dataset>,
    userdef: Vec<H5Dataset>,
    mask: Option<H5Dataset>,
    n: usize,
    pipeline: Option<FilterPipeline>,
    roi: (usize, usize),
    frame_bytes: Vec<u8>,
}

impl std::fmt::Debug for RtdcWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RtdcWriter")
            .field("path", &self.path)
            .field("events", &self.n)
            .finish()
    }
}

fn pipeline(c: Compression) -> FilterPipeline {
    let mut p = match c {
        Compression::None => FilterPipeline {
            filters: Vec::new(),
        },
        Compression::Gzip(l) => FilterPipeline::deflate(l),
        Compression::Zstd(l) => FilterPipeline::zstd(l),
    };
    p.filters.push(Filter {
        id: FILTER_FLETCHER32,
        flags: FLAG_MANDATORY,
        cd_values: Vec::new(),
    });
    p
}

impl RtdcWriter {
    /// Creates (truncates) `path` and writes the root attributes, logs and the empty
    /// feature datasets.
    ///
    /// # Errors
    /// [`WriteError::Invalid`] for more than 10 extras or a zero ROI with masks;
    /// [`WriteError::Hdf5`] naming the object that could not be written.
    pub fn create(path: impl AsRef<Path>, meta: &WriteMeta) -> Result<RtdcWriter, WriteError> {
        let path = path.as_ref().to_path_buf();
        let invalid = |why: String| WriteError::Invalid {
            file: path.clone(),
            why,
        };
        if meta.userdef.len() > 10 {
            return Err(invalid(format!(
                "{} extra features, dclab has only userdef0..userdef9",
                meta.userdef.len()
            )));
        }
        if meta.masks && (meta.roi_size_x == 0 || meta.roi_size_y == 0) {
            return Err(invalid("masks need a non-zero ROI size".into()));
        }
        let h5 = |object: &str| {
            let file = path.clone();
            let object = object.to_string();
            move |source| WriteError::Hdf5 {
                file,
                object,
                source: Box::new(source),
            }
        };
        let file = H5File::create(&path).map_err(|source| WriteError::Create {
            file: path.clone(),
            source: Box::new(source),
        })?;
        let s = |file: &H5File, k: &str, v: &str| file.set_attr_string(k, v).map_err(h5(k));
        let i = |file: &H5File, k: &str, v: i64| file.set_attr_numeric(k, &v).map_err(h5(k));
        let f = |file: &H5File, k: &str, v: f64| file.set_attr_numeric(k, &v).map_err(h5(k));
        s(&file, "experiment:sample", &meta.sample)?;
        i(&file, "experiment:run index", meta.run_index)?;
        s(&file, "experiment:date", &meta.date)?;
        s(&file, "experiment:time", &meta.time)?;
        f(&file, "imaging:pixel size", meta.pixel_size_um)?;
        f(&file, "imaging:frame rate", meta.frame_rate_hz)?;
        i(&file, "imaging:roi size x", meta.roi_size_x as i64)?;
        i(&file, "imaging:roi size y", meta.roi_size_y as i64)?;
        i(&file, "imaging:roi position x", meta.roi_position_x)?;
        i(&file, "imaging:roi position y", meta.roi_position_y)?;
        s(&file, "imaging:flash device", &meta.flash_device)?;
        f(&file, "imaging:flash duration", meta.flash_duration_us)?;
        s(&file, "setup:identifier", &meta.identifier)?;
        f(&file, "setup:channel width", meta.channel_width_um)?;
        s(&file, "setup:chip region", &meta.chip_region)?;
        f(&file, "setup:flow rate", meta.flow_rate_ul_s)?;
        f(&file, "setup:flow rate sample", meta.flow_rate_sample_ul_s)?;
        f(&file, "setup:flow rate sheath", meta.flow_rate_sheath_ul_s)?;
        s(&file, "setup:medium", &meta.medium)?;
        s(&file, "setup:module composition", &meta.module_composition)?;
        s(&file, "setup:software version", &meta.software_version)?;
        f(&file, "setup:temperature", meta.temperature_c)?;
        for (k, text) in meta.userdef.iter().enumerate() {
            s(&file, &format!("user:userdef{k}"), text)?;
        }
        for (k, v) in &meta.user {
            if k.contains(':') || k.trim().is_empty() {
                return Err(invalid(format!(
                    "user attribute key {k:?} must be non-empty and contain no ':'"
                )));
            }
            s(&file, &format!("user:{k}"), v)?;
        }

        let pl = pipeline(meta.compression);
        let mut logs = meta.logs.clone();
        if !meta.userdef.is_empty() {
            logs.push(Log {
                name: "guvsort-userdef".into(),
                lines: meta
                    .userdef
                    .iter()
                    .enumerate()
                    .map(|(k, t)| format!("userdef{k}: {t}"))
                    .collect(),
            });
        }
        if !logs.is_empty() {
            file.create_group("logs").map_err(h5("logs"))?;
        }
        for log in &logs {
            let name = format!("logs/{}", log.name);
            if log.name.is_empty() || log.name.contains('/') || log.lines.is_empty() {
                return Err(invalid(format!(
                    "log {:?}: the name must be non-empty without '/', and it needs a line",
                    log.name
                )));
            }
            let width = log
                .lines
                .iter()
                .map(|l| l.len())
                .max()
                .unwrap_or(0)
                .max(LOG_MIN_WIDTH);
            let mut bytes = vec![0u8; width * log.lines.len()];
            for (j, l) in log.lines.iter().enumerate() {
                bytes[j * width..j * width + l.len()].copy_from_slice(l.as_bytes());
            }
            let ds = file
                .new_dataset::<u8>()
                .datatype(DatatypeMessage::fixed_string(width as u32))
                .shape([log.lines.len()])
                .chunk(&[log.lines.len()])
                .max_shape(&[None])
                .filter_pipeline(pl.clone())
                .create(&name)
                .map_err(h5(&name))?;
            ds.write_raw_bytes(&bytes).map_err(h5(&name))?;
        }

        file.create_group("events").map_err(h5("events"))?;
        file.create_group("events/contour")
            .map_err(h5("events/contour"))?;
        let scalar = |name: &str| -> Result<H5Dataset, WriteError> {
            let full = format!("events/{name}");
            file.new_dataset::<f64>()
                .shape([0usize])
                .chunk(&[CHUNK_EVENTS])
                .max_shape(&[None])
                .filter_pipeline(pl.clone())
                .create(&full)
                .map_err(h5(&full))
        };
        let scalars = SCALAR_FEATURES
            .iter()
            .map(|n| scalar(n))
            .collect::<Result<Vec<_>, _>>()?;
        let userdef = (0..meta.userdef.len())
            .map(|k| scalar(&format!("userdef{k}")))
            .collect::<Result<Vec<_>, _>>()?;
        let roi = (meta.roi_size_x as usize, meta.roi_size_y as usize);
        let mask = if meta.masks {
            let ds = file
                .new_dataset::<u8>()
                .shape([0usize, roi.1, roi.0])
                .chunk(&[MASK_CHUNK_EVENTS, roi.1, roi.0])
                .max_shape(&[None, Some(roi.1), Some(roi.0)])
                .filter_pipeline(pl.clone())
                .create("events/mask")
                .map_err(h5("events/mask"))?;
            for (k, v) in [
                ("CLASS", "IMAGE"),
                ("IMAGE_SUBCLASS", "IMAGE_GRAYSCALE"),
                ("IMAGE_VERSION", "1.2"),
            ] {
                ds.set_attr_typed(
                    k,
                    DatatypeMessage::fixed_string(v.len() as u32),
                    v.as_bytes().to_vec(),
                )
                .map_err(h5(&format!("events/mask@{k}")))?;
            }
            Some(ds)
        } else {
            None
        };
        Ok(RtdcWriter {
            path,
            file: Some(file),
            scalars,
            userdef,
            mask,
            n: 0,
            pipeline: Some(pl),
            roi,
            frame_bytes: Vec::new(),
        })
    }

    /// The number of events written so far.
    pub fn len(&self) -> usize {
        self.n
    }

    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    fn err(&self, object: String) -> impl FnOnce(rust_hdf5::Hdf5Error) -> WriteError {
        let file = self.path.clone();
        move |source| WriteError::Hdf5 {
            file,
            object,
            source: Box::new(source),
        }
    }

    fn invalid(&self, why: String) -> WriteError {
        WriteError::Invalid {
            file: self.path.clone(),
            why,
        }
    }

    /// Appends one event without mask. `extras` must hold one value per
    /// [`WriteMeta::userdef`] entry.
    ///
    /// # Errors
    /// [`WriteError::Invalid`] for an empty contour, a wrong number of extras, or when
    /// the file stores masks; [`WriteError::Hdf5`] naming the dataset.
    pub fn push_event(
        &mut self,
        contour: &[Point],
        features: &EventFeatures,
        extras: &[f64],
    ) -> Result<(), WriteError> {
        if self.mask.is_some() {
            return Err(self.invalid(format!(
                "event {}: this file stores masks, use push_event_with_mask",
                self.n
            )));
        }
        self.push_inner(contour, features, extras, None)
    }

    /// Appends one event with its mask: `roi_size_y × roi_size_x` bytes, row-major,
    /// nonzero inside (stored as 255).
    ///
    /// # Errors
    /// As [`RtdcWriter::push_event`], and for a mask of the wrong size or a file
    /// created without masks.
    pub fn push_event_with_mask(
        &mut self,
        contour: &[Point],
        features: &EventFeatures,
        extras: &[f64],
        mask: &[u8],
    ) -> Result<(), WriteError> {
        if self.mask.is_none() {
            return Err(self.invalid(format!(
                "event {}: this file was created without masks (WriteMeta::masks)",
                self.n
            )));
        }
        if mask.len() != self.roi.0 * self.roi.1 {
            return Err(self.invalid(format!(
                "event {}: mask has {} bytes, the ROI {}×{} needs {}",
                self.n,
                mask.len(),
                self.roi.0,
                self.roi.1,
                self.roi.0 * self.roi.1
            )));
        }
        self.push_inner(contour, features, extras, Some(mask))
    }

    fn push_inner(
        &mut self,
        contour: &[Point],
        features: &EventFeatures,
        extras: &[f64],
        mask: Option<&[u8]>,
    ) -> Result<(), WriteError> {
        let i = self.n;
        if contour.is_empty() {
            return Err(self.invalid(format!("event {i}: empty contour")));
        }
        if extras.len() != self.userdef.len() {
            return Err(self.invalid(format!(
                "event {i}: {} extra values, the file declares {} userdef features",
                extras.len(),
                self.userdef.len()
            )));
        }
        let file = self
            .file
            .as_ref()
            .ok_or_else(|| self.invalid("writer already finished".into()))?;
        let name = format!("events/contour/{i}");
        let xy: Vec<i32> = contour.iter().flat_map(|p| [p.x, p.y]).collect();
        let pl = self
            .pipeline
            .clone()
            .expect("pipeline lives as long as the file");
        let ds = file
            .new_dataset::<i32>()
            .shape([contour.len(), 2])
            .chunk(&[contour.len(), 2])
            .filter_pipeline(pl)
            .create(&name)
            .map_err(self.err(name.clone()))?;
        ds.write_raw(&xy).map_err(self.err(name))?;
        let f = &features.shape;
        let values = [
            f.area_um,
            f.deform,
            f.area_msd,
            f.area_cvx,
            f.area_ratio,
            f.pos_x,
            f.pos_y,
            f.size_x,
            f.size_y,
            (i + 1) as f64,
            features.frame as f64,
            features.time_s,
        ];
        for (k, (ds, v)) in self.scalars.iter().zip(values).enumerate() {
            ds.append(&[v])
                .map_err(self.err(format!("events/{}", SCALAR_FEATURES[k])))?;
        }
        for (k, (ds, v)) in self.userdef.iter().zip(extras).enumerate() {
            ds.append(&[*v])
                .map_err(self.err(format!("events/userdef{k}")))?;
        }
        if let (Some(ds), Some(m)) = (&self.mask, mask) {
            self.frame_bytes.clear();
            self.frame_bytes
                .extend(m.iter().map(|&b| if b != 0 { 255u8 } else { 0 }));
            ds.append(&self.frame_bytes)
                .map_err(self.err("events/mask".into()))?;
        }
        self.n += 1;
        Ok(())
    }

    /// Writes `experiment:event count`, flushes and closes the file. Returns the
    /// number of events.
    ///
    /// # Errors
    /// [`WriteError::Hdf5`] naming the attribute or the file.
    pub fn finish(mut self) -> Result<usize, WriteError> {
        let file = self
            .file
            .take()
            .ok_or_else(|| self.invalid("writer already finished".into()))?;
        file.set_attr_numeric("experiment:event count", &(self.n as i64))
            .map_err(self.err("experiment:event count".into()))?;
        self.scalars.clear();
        self.userdef.clear();
        self.mask = None;
        file.close().map_err(self.err("/".into()))?;
        Ok(self.n)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    #[test]
    fn rejects_bad_input_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("bad.rtdc");
        let mut meta = WriteMeta::channel("t", 0.34, 20.0, 0.04, "CellCarrierB", 23.7);
        meta.userdef = (0..11).map(|k| format!("x{k}")).collect();
        let e = RtdcWriter::create(&p, &meta).unwrap_err().to_string();
        assert!(e.contains("bad.rtdc") && e.contains("11 extra"), "{e}");
        // A file in a directory that is not there: the error says which directory.
        let lost = dir.path().join("no such dir").join("x.rtdc");
        let Err(e) = RtdcWriter::create(
            &lost,
            &WriteMeta::channel("t", 0.34, 20.0, 0.04, "CellCarrierB", 23.7),
        ) else {
            panic!("no directory, no file");
        };
        let e = e.to_string();
        assert!(
            e.contains("cannot create")
                && e.contains(&format!(
                    "directory {} does not exist",
                    lost.parent().unwrap().display()
                )),
            "{e}"
        );
        meta.userdef = vec!["true K".into()];
        let mut w = RtdcWriter::create(&p, &meta).unwrap();
        let e = w
            .push_event(&[], &EventFeatures::default(), &[1.0])
            .unwrap_err()
            .to_string();
        assert!(e.contains("bad.rtdc") && e.contains("empty contour"), "{e}");
        let c = [Point::new(0, 0), Point::new(1, 0), Point::new(0, 1)];
        let e = w
            .push_event(&c, &EventFeatures::default(), &[])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("0 extra values") && e.contains("1 userdef"),
            "{e}"
        );
        let e = w
            .push_event_with_mask(&c, &EventFeatures::default(), &[1.0], &[0; 4])
            .unwrap_err()
            .to_string();
        assert!(e.contains("without masks"), "{e}");
        w.push_event(&c, &EventFeatures::default(), &[1.0]).unwrap();
        assert_eq!(w.finish().unwrap(), 1);
    }

    /// Written values come back through rust-hdf5's reader exactly.
    #[test]
    fn round_trip_with_rust_hdf5() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("rt.rtdc");
        let mut meta = WriteMeta::channel("rt", 0.34, 20.0, 0.04, "CellCarrierB", 23.7);
        meta.userdef = vec!["true K (N/m)".into()];
        meta.masks = true;
        meta.roi_size_x = 8;
        meta.roi_size_y = 4;
        meta.logs.push(Log {
            name: "cfg".into(),
            lines: vec!["a = 1".into(), "b = 2".into()],
        });
        let mut w = RtdcWriter::create(&p, &meta).unwrap();
        let c0 = vec![
            Point::new(1, 1),
            Point::new(3, 1),
            Point::new(3, 2),
            Point::new(1, 2),
        ];
        let mut m = vec![0u8; 32];
        for (x, y) in [(1, 1), (2, 1), (3, 1), (1, 2), (2, 2), (3, 2)] {
            m[y * 8 + x] = 1;
        }
        let n_events = 2000; // more than one chunk of scalars and of masks
        for i in 0..n_events {
            let mut c = c0.clone();
            c[0].x = (i % 2) as i32;
            let ef = EventFeatures {
                shape: Features {
                    area_um: i as f64 * 0.5,
                    deform: 0.01,
                    ..Features::default()
                },
                frame: 3 * i as u64,
                time_s: i as f64 / 2000.0,
            };
            w.push_event_with_mask(&c, &ef, &[i as f64 * 0.25], &m)
                .unwrap();
        }
        assert_eq!(w.finish().unwrap(), n_events);

        let f = H5File::open(&p).unwrap();
        assert_eq!(f.attr_string("setup:medium").unwrap(), "CellCarrierB");
        assert_eq!(f.attr_string("user:userdef0").unwrap(), "true K (N/m)");
        let area = f
            .dataset("events/area_um")
            .unwrap()
            .read_raw::<f64>()
            .unwrap();
        assert_eq!(area.len(), n_events);
        assert!(area.iter().enumerate().all(|(i, &a)| a == i as f64 * 0.5));
        let idx = f
            .dataset("events/index")
            .unwrap()
            .read_raw::<f64>()
            .unwrap();
        assert_eq!(idx[0], 1.0);
        assert_eq!(idx[n_events - 1], n_events as f64);
        let u = f
            .dataset("events/userdef0")
            .unwrap()
            .read_raw::<f64>()
            .unwrap();
        assert_eq!(u[1999], 1999.0 * 0.25);
        let c = f.dataset("events/contour/1").unwrap();
        assert_eq!(c.shape(), vec![4, 2]);
        assert_eq!(c.read_raw::<i32>().unwrap(), vec![1, 1, 3, 1, 3, 2, 1, 2]);
        let mask = f.dataset("events/mask").unwrap();
        assert_eq!(mask.shape(), vec![n_events, 4, 8]);
        let last = mask
            .read_slice::<u8>(&[n_events - 1, 0, 0], &[1, 4, 8])
            .unwrap();
        assert_eq!(last.iter().filter(|&&b| b == 255).count(), 6);
        assert_eq!(last[2 * 8 + 3], 255);
        assert!(last.iter().all(|&b| b == 0 || b == 255));
    }

    /// The Python with dclab (`$GUVSORT_PYTHON`, which `.ci/run` sets to its venv, else
    /// `/tmp/venv/bin/python`), or the reason there is none. Under CI (`CI` set) a missing
    /// dclab is a failure, not a skip.
    pub(crate) fn dclab_python() -> Result<String, String> {
        let py = std::env::var("GUVSORT_PYTHON").unwrap_or_else(|_| "/tmp/venv/bin/python".into());
        let r = match std::process::Command::new(&py)
            .args(["-c", "import dclab, h5py, scipy"])
            .output()
        {
            Ok(o) if o.status.success() => return Ok(py),
            Ok(o) => Err(format!(
                "{py} lacks dclab/h5py/scipy: {}",
                String::from_utf8_lossy(&o.stderr).trim()
            )),
            Err(e) => Err(format!("{py} not runnable: {e}")),
        };
        if std::env::var_os("CI").is_some() {
            panic!(
                "CI must run the dclab cross-check: {}",
                r.as_ref().unwrap_err()
            );
        }
        r
    }

    /// Runs scripts/check_dclab.py on `path`; `None` (with "SKIPPED" printed) without dclab.
    pub(crate) fn run_dclab_check(path: &Path) -> Option<String> {
        let py = match dclab_python() {
            Ok(p) => p,
            Err(why) => {
                println!("SKIPPED: dclab check of {}: {why}", path.display());
                return None;
            }
        };
        let script = concat!(env!("CARGO_MANIFEST_DIR"), "/../scripts/check_dclab.py");
        let o = std::process::Command::new(&py)
            .arg(script)
            .arg(path)
            .output()
            .expect("run check_dclab.py");
        let out = format!(
            "{}{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        );
        println!("{out}");
        assert!(
            o.status.success(),
            "check_dclab.py failed on {}:\n{out}",
            path.display()
        );
        Some(out)
    }

    /// dclab opens a file of rectangles with masks, finds no integrity violation, and
    /// its contours and the script's recomputed features agree with what was stored.
    #[test]
    fn dclab_accepts_written_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("rects.rtdc");
        let mut meta = WriteMeta::channel("rects", 0.34, 20.0, 0.04, "CellCarrierB", 23.7);
        meta.userdef = vec!["true K (N/m)".into(), "true class".into()];
        meta.masks = true;
        meta.logs.push(Log {
            name: "guvsort-config".into(),
            lines: vec!["scene = test".into()],
        });
        let mut w = RtdcWriter::create(&p, &meta).unwrap();
        let mut fx = guvsort_core::features::FeatureExtractor::new();
        for i in 0..40i32 {
            let (x0, y0, wd, ht) = (20 + i, 30 + i % 5, 10 + i % 7, 8 + i % 3);
            // Boundary pixels of the filled rectangle, in Shape-In's orientation
            // (negative shoelace sign in x, y; dclab's volume assumes it).
            let mut c = Vec::new();
            for x in x0..x0 + wd {
                c.push(Point::new(x, y0));
            }
            for y in y0 + 1..y0 + ht {
                c.push(Point::new(x0 + wd - 1, y));
            }
            for x in (x0..x0 + wd - 1).rev() {
                c.push(Point::new(x, y0 + ht - 1));
            }
            for y in (y0 + 1..y0 + ht - 1).rev() {
                c.push(Point::new(x0, y));
            }
            c.reverse();
            let mut m = vec![0u8; 250 * 80];
            for y in y0..y0 + ht {
                for x in x0..x0 + wd {
                    m[(y * 250 + x) as usize] = 1;
                }
            }
            let shape = fx.compute(&c, 0.34).unwrap();
            let ef = EventFeatures {
                shape,
                frame: 10 * i as u64 + 1,
                time_s: (10 * i + 1) as f64 / 2000.0,
            };
            w.push_event_with_mask(&c, &ef, &[0.2, 1.0], &m).unwrap();
        }
        w.finish().unwrap();
        if let Some(out) = run_dclab_check(&p) {
            assert!(out.contains(": 40 events"), "{out}");
            assert!(
                out.contains("masks: dclab's tracer agrees with the stored contour on 40 of 40"),
                "{out}"
            );
            assert!(
                out.contains("userdef0"),
                "the userdef features are visible to dclab: {out}"
            );
        }
    }
}
