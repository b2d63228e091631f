//! Crash-safe recording of the sorter's per-event results to `.rtdc` files that dclab
//! and Shape-Out open.
//!
//! # Why segments, not rust-hdf5's SWMR writer
//! dclab reads contours only as one dataset per event (`events/contour/<i>`, see
//! dclab's `H5ContourEvent`). rust-hdf5 0.7.16's SWMR writer (`swmr::SwmrFileWriter`)
//! makes *appends to datasets that existed at `start_swmr`* durable (`flush`: chunk
//! index → object headers in place → superblock, each fsync'd), but a dataset or group
//! created after `start_swmr` is a structural change that only `close` commits (its own
//! tests `group_created_after_start_swmr_committed_at_close`,
//! `hardlink_after_start_swmr_committed_at_close`): a killed process loses every
//! contour. Its files also carry the SWMR-write flag in the superblock, which libhdf5
//! (h5py, hence dclab) refuses to open after a crash until `h5clear` is run. Plain
//! `H5File::flush` leaves object headers and the superblock to `close` (see
//! [`crate::rtdc_write`]). So neither gives "a killed process leaves a file dclab
//! opens".
//!
//! What does: **closed segment files**. The recorder writes events into
//! `<stem>.seg<k>.rtdc.partial` with [`RtdcWriter`]; a *flush* (every
//! [`RecorderConfig::flush_every_events`] events, every [`RecorderConfig::flush_every`]
//! of wall time with events pending, or on [`RecordSender::request_flush`]) runs
//! `finish()` on it, fsyncs it, renames it to `<stem>.seg<k>.rtdc` (atomic on POSIX),
//! fsyncs the directory and then appends one line to the index `<stem>.segments.tsv`
//! (fsync'd). Any `*.seg<k>.rtdc` file is therefore a complete `.rtdc` file; a kill
//! loses only the `.partial` segment (events since the last flush). On
//! [`Recorder::finish`] the segments are merged into the single file `<stem>.rtdc`
//! (written as `.partial` and renamed) with the final population report as a log, and
//! the segments and the index are removed. After a crash, [`recover`] does the same
//! merge from the index (the segments are also usable as they are, e.g.
//! `dclab join`).
//!
//! # Never blocking the decision path
//! The recorder owns a thread. The service hands it events through
//! [`RecordSender::try_record`]: the scalar part is a small `Copy` [`EventRecord`], the
//! contour is copied into a buffer taken from a fixed pool (no allocation once the
//! pool's buffers have grown to the contour size), and both go through a bounded
//! crossbeam channel with `try_send`. A full channel or an empty pool counts the event
//! in `record_dropped` ([`RecorderStats::dropped`]) and returns `false` at once.
//!
//! # Use from the service
//! At measurement start `Recorder::start(RecorderConfig::new(path, meta, config_text))`
//! (`meta` from the measurement, `userdef` left empty); give the decision loop a
//! [`Recorder::sender`]; per decided event `sender.try_record_u16(&EventRecord {
//! features, decision }, event.points())` (ignore the `bool`, the drop is counted;
//! report [`RecordSender::stats`]`().dropped` as `record_dropped`); at shutdown
//! `recorder.finish(Some(&last_report))`. At startup, if [`segments`] of the target
//! path is non-empty, an earlier run crashed: call [`recover`] (or pick a new path).
//! `guvsort serve --record OUT.rtdc` (or `[record] path` in the scene config) does
//! exactly this (the serve loop in `guvsort-service`); `guvsort analyze --export OUT.rtdc`
//! writes a batch analysis in the same userdef layout
//! ([`crate::export::EXPORT_USERDEF`], which adds `userdef9`, law flags).
//!
//! # Layout of the recorded files
//! As [`crate::rtdc_write`]: contours `events/contour/<i>`, Shape-In features
//! (`area_um`, `deform` uncorrected, `area_msd`, `area_cvx`, `area_ratio`, `pos_x`,
//! `pos_y`, `size_x`, `size_y`, `index` 1-based in the file, `frame`, `time`), and the
//! sorter's results as dclab user-defined features, documented in the root attributes
//! `user:userdef<k>` and the log `logs/guvsort-userdef`:
//!
//! | feature | content |
//! |---|---|
//! | `userdef0` | ln K, direct law, K in N/m; NaN when there is none (rejected, censored) |
//! | `userdef1` | K, direct law, N/m (exp of `userdef0`) |
//! | `userdef2` | class (mixture component), −1 none |
//! | `userdef3` | posterior probability of that class; NaN when absent |
//! | `userdef4` | verdict code: 0 no sort, 1 sort, 2 reject (`guvsort_proto::Verdict`) |
//! | `userdef5` | reason code (`guvsort_proto::ReasonCode`, e.g. 0 SORT, 9 STIFF_CENSORED) |
//! | `userdef6` | deformation after pixelation correction; NaN when absent |
//! | `userdef7` | the service's event index (0-based, from the acquisition) |
//! | `userdef8` | decision latency in µs (send − receipt, sorter clock); NaN when not stamped |
//!
//! Logs: `logs/guvsort-config` (the service configuration text, one line per line),
//! `logs/guvsort-userdef`, and in the merged file `logs/guvsort-population` (the final
//! population report as JSON, `guvsort_proto::PopulationSummary`) and
//! `logs/guvsort-record` (segments merged, events dropped).

use crate::rtdc_write::{EventFeatures, Log, RtdcWriter, WriteError, WriteMeta};
use crate::{AttrValue, IoError, RtdcFile};
use crossbeam_channel::{bounded, Receiver, RecvTimeoutError, Sender, TrySendError};
use guvsort_core::features::Features;
use guvsort_core::geometry::Point;
use guvsort_proto::{decision_flags, PointU16, PopulationReport, PopulationSummary, SortDecision};
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Meaning of `userdef0..userdef8` (see the module docs), written to every file.
pub const USERDEF: [&str; 9] = [
    "ln K direct law (K in N/m); NaN = none",
    "K direct law (N/m); NaN = none",
    "class (mixture component); -1 = none",
    "posterior probability of the class; NaN = absent",
    "verdict code: 0 no sort, 1 sort, 2 reject",
    "reason code (guvsort_proto::ReasonCode)",
    "deformation after pixelation correction; NaN = absent",
    "guvsort event index (0-based, from the acquisition)",
    "decision latency (us, send - receipt); NaN = not stamped",
];

/// Index of a result in [`USERDEF`] / `userdef<k>`.
pub mod userdef {
    pub const LN_K: usize = 0;
    pub const K: usize = 1;
    pub const CLASS: usize = 2;
    pub const POSTERIOR: usize = 3;
    pub const VERDICT: usize = 4;
    pub const REASON: usize = 5;
    pub const DEFORM_CORRECTED: usize = 6;
    pub const EVENT_INDEX: usize = 7;
    pub const LATENCY_US: usize = 8;
}

/// The scalar part of one recorded event: what the service knows after deciding.
/// `Copy` and small (≈ 190 bytes), so queueing it costs no allocation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EventRecord {
    /// Shape-In features of the contour (uncorrected), camera frame and time.
    pub features: EventFeatures,
    /// The decision as sent (event index, verdict, reason, class, posterior, ln K,
    /// corrected D, timestamps).
    pub decision: SortDecision,
}

impl EventRecord {
    /// The `userdef0..8` values, in [`USERDEF`] order.
    pub fn extras(&self) -> [f64; 9] {
        let d = &self.decision;
        let has = |bit: u32| d.flags & bit != 0;
        let ln_k = if has(decision_flags::HAS_LN_K) {
            d.ln_k
        } else {
            f64::NAN
        };
        let latency = if d.send_ns >= d.recv_ns && d.recv_ns != 0 {
            (d.send_ns - d.recv_ns) as f64 / 1e3
        } else {
            f64::NAN
        };
        [
            ln_k,
            ln_k.exp(),
            d.class as f64,
            if has(decision_flags::HAS_POSTERIOR) {
                d.posterior as f64
            } else {
                f64::NAN
            },
            d.verdict as f64,
            d.reason as f64,
            if has(decision_flags::HAS_DEFORM) {
                d.deform_corrected as f64
            } else {
                f64::NAN
            },
            d.event_index as f64,
            latency,
        ]
    }
}

/// Where and how often to record.
#[derive(Debug, Clone)]
pub struct RecorderConfig {
    /// The final file, e.g. `run1.rtdc`; segments and the index go next to it.
    pub path: PathBuf,
    /// Root attributes of every file (its `userdef` is replaced by [`USERDEF`]).
    pub meta: WriteMeta,
    /// The service configuration, stored as `logs/guvsort-config`.
    pub config_text: String,
    /// Close a segment after this many events (≥ 1).
    pub flush_every_events: usize,
    /// Close a segment with pending events after this much time.
    pub flush_every: Duration,
    /// Capacity of the queue (and of the contour buffer pool).
    pub queue: usize,
}

impl RecorderConfig {
    /// Defaults: flush every 5000 events or 2 s, queue of 4096 events.
    pub fn new(path: impl Into<PathBuf>, meta: WriteMeta, config_text: impl Into<String>) -> Self {
        RecorderConfig {
            path: path.into(),
            meta,
            config_text: config_text.into(),
            flush_every_events: 5000,
            flush_every: Duration::from_secs(2),
            queue: 4096,
        }
    }
}

/// A recording failure. Messages name the file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RecordError {
    /// Writing a segment or the merged file failed (boxed: the error is large).
    #[error(transparent)]
    Write(Box<WriteError>),
    /// Reading a segment back for the merge failed.
    #[error(transparent)]
    Read(Box<IoError>),
    #[error("{}: {source}", path.display())]
    Os {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: {why}", path.display())]
    Invalid { path: PathBuf, why: String },
    #[error("recorder thread panicked")]
    Panicked,
}

impl From<WriteError> for RecordError {
    fn from(e: WriteError) -> Self {
        RecordError::Write(Box::new(e))
    }
}

impl From<IoError> for RecordError {
    fn from(e: IoError) -> Self {
        RecordError::Read(Box::new(e))
    }
}

fn os(path: &Path) -> impl FnOnce(std::io::Error) -> RecordError + '_ {
    move |source| RecordError::Os {
        path: path.to_path_buf(),
        source,
    }
}

/// Counters shared by the recorder thread and the senders.
#[derive(Debug, Default)]
struct Counters {
    dropped: AtomicU64,
    written: AtomicU64,
    flushed: AtomicU64,
    segments: AtomicU64,
    flushes: AtomicU64,
    failed: AtomicU64,
}

/// A snapshot of the recorder's counters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RecorderStats {
    /// `record_dropped`: events not queued (queue full or no free buffer).
    pub dropped: u64,
    /// Events written to segments (closed or the open one).
    pub written: u64,
    /// Events in closed segments: what survives a kill.
    pub flushed: u64,
    /// Closed segments.
    pub segments: u64,
    /// Completed flushes (requested or periodic; a flush with nothing pending counts too).
    pub flushes: u64,
    /// Events lost after a write error (the recorder stops writing at the first one).
    pub failed: u64,
}

impl Counters {
    fn snapshot(&self) -> RecorderStats {
        let l = |a: &AtomicU64| a.load(Ordering::Acquire);
        RecorderStats {
            dropped: l(&self.dropped),
            written: l(&self.written),
            flushed: l(&self.flushed),
            segments: l(&self.segments),
            flushes: l(&self.flushes),
            failed: l(&self.failed),
        }
    }
}

enum Msg {
    Event(EventRecord, Vec<Point>),
    Flush,
    Finish(Option<Box<PopulationReport>>),
    /// Every sender dropped without `finish`: close the open segment, no merge.
    Gone,
}

/// The hot-path handle: cheap to clone, never blocks.
#[derive(Clone)]
pub struct RecordSender {
    tx: Sender<Msg>,
    pool: Receiver<Vec<Point>>,
    pool_back: Sender<Vec<Point>>,
    counters: Arc<Counters>,
}

impl std::fmt::Debug for RecordSender {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RecordSender")
            .field("stats", &self.counters.snapshot())
            .finish()
    }
}

impl RecordSender {
    fn send_with(&self, rec: &EventRecord, fill: impl FnOnce(&mut Vec<Point>)) -> bool {
        let Ok(mut buf) = self.pool.try_recv() else {
            self.counters.dropped.fetch_add(1, Ordering::Relaxed);
            return false;
        };
        buf.clear();
        fill(&mut buf);
        match self.tx.try_send(Msg::Event(*rec, buf)) {
            Ok(()) => true,
            Err(TrySendError::Full(m)) | Err(TrySendError::Disconnected(m)) => {
                if let Msg::Event(_, buf) = m {
                    let _ = self.pool_back.try_send(buf);
                }
                self.counters.dropped.fetch_add(1, Ordering::Relaxed);
                false
            }
        }
    }

    /// Queues one event; `false` (and `record_dropped` + 1) if the queue is full.
    /// Never blocks; allocates only while a pool buffer grows to a new contour size.
    pub fn try_record(&self, rec: &EventRecord, contour: &[Point]) -> bool {
        self.send_with(rec, |b| b.extend_from_slice(contour))
    }

    /// As [`try_record`](Self::try_record) for a wire contour (`ContourEvent::points()`).
    pub fn try_record_u16(&self, rec: &EventRecord, contour: &[PointU16]) -> bool {
        self.send_with(rec, |b| {
            b.extend(contour.iter().map(|p| Point::new(p.x as i32, p.y as i32)))
        })
    }

    /// Asks the recorder to close the open segment now; `false` if the queue is full.
    pub fn request_flush(&self) -> bool {
        self.tx.try_send(Msg::Flush).is_ok()
    }

    /// The counters now.
    pub fn stats(&self) -> RecorderStats {
        self.counters.snapshot()
    }
}

/// What a finished or recovered recording holds.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordSummary {
    /// The merged file.
    pub path: PathBuf,
    /// Events in it.
    pub events: usize,
    /// Segments merged.
    pub segments: usize,
    /// Counters at the end (zero for [`recover`], which cannot know them).
    pub stats: RecorderStats,
}

/// The recorder: a thread writing segments, fed by [`RecordSender`]s.
pub struct Recorder {
    sender: RecordSender,
    thread: Option<JoinHandle<Result<RecordSummary, RecordError>>>,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder")
            .field("stats", &self.sender.stats())
            .finish()
    }
}

/// File names of a recording at `path` (`dir/stem.rtdc`).
#[derive(Debug, Clone)]
struct Names {
    dir: PathBuf,
    stem: String,
    path: PathBuf,
}

impl Names {
    fn new(path: &Path) -> Result<Names, RecordError> {
        let stem = path
            .file_stem()
            .and_then(|s| s.to_str())
            .filter(|s| !s.is_empty());
        let Some(stem) = stem else {
            return Err(RecordError::Invalid {
                path: path.into(),
                why: "needs a UTF-8 file name".into(),
            });
        };
        let dir = path
            .parent()
            .map(Path::to_path_buf)
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or_else(|| PathBuf::from("."));
        Ok(Names {
            dir,
            stem: stem.to_string(),
            path: path.to_path_buf(),
        })
    }
    fn segment(&self, k: usize) -> PathBuf {
        self.dir.join(format!("{}.seg{k:05}.rtdc", self.stem))
    }
    fn partial(p: &Path) -> PathBuf {
        let mut s = p.as_os_str().to_owned();
        s.push(".partial");
        PathBuf::from(s)
    }
    fn index(&self) -> PathBuf {
        self.dir.join(format!("{}.segments.tsv", self.stem))
    }
}

/// The segment files of the recording at `path` (the final name, `stem.rtdc`) that
/// the index lists and that exist, in order: each a complete `.rtdc` file. What is
/// left after a crash.
///
/// # Errors
/// [`RecordError::Os`] if the index cannot be read.
pub fn segments(path: impl AsRef<Path>) -> Result<Vec<PathBuf>, RecordError> {
    let names = Names::new(path.as_ref())?;
    let index = names.index();
    let text = match std::fs::read_to_string(&index) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(os(&index)(e)),
    };
    // Only complete lines (a kill may tear the last one); the file must exist.
    let mut out = Vec::new();
    let complete = match text.rfind('\n') {
        Some(i) => &text[..=i],
        None => "",
    };
    for line in complete
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
    {
        if let Some(name) = line.split('\t').nth(1) {
            let p = names.dir.join(name);
            if p.is_file() {
                out.push(p);
            }
        }
    }
    Ok(out)
}

fn fsync_dir(dir: &Path) -> Result<(), RecordError> {
    File::open(dir).and_then(|d| d.sync_all()).map_err(os(dir))
}

struct Worker {
    names: Names,
    meta: WriteMeta,
    logs: Vec<Log>,
    flush_every_events: usize,
    counters: Arc<Counters>,
    open: Option<(RtdcWriter, PathBuf, u64)>,
    next_segment: usize,
    rows: u64,
    index: File,
}

impl Worker {
    fn open_segment(&mut self, first_event: u64) -> Result<(), RecordError> {
        let k = self.next_segment;
        let partial = Names::partial(&self.names.segment(k));
        let mut meta = self.meta.clone();
        meta.logs = self.logs.clone();
        meta.logs.push(Log {
            name: "guvsort-segment".into(),
            lines: vec![format!(
                "segment {k} of recording {}, first row {}",
                self.names.stem, self.rows
            )],
        });
        let w = RtdcWriter::create(&partial, &meta)?;
        self.open = Some((w, partial, first_event));
        Ok(())
    }

    fn write(&mut self, rec: &EventRecord, contour: &[Point]) -> Result<(), RecordError> {
        if self.open.is_none() {
            self.open_segment(rec.decision.event_index)?;
        }
        let (w, _, _) = self.open.as_mut().expect("segment just opened");
        w.push_event(contour, &rec.features, &rec.extras())?;
        self.counters.written.fetch_add(1, Ordering::Release);
        if w.len() >= self.flush_every_events {
            self.close_segment(rec.decision.event_index)?;
        }
        Ok(())
    }

    /// Closes the open segment: finish, fsync, rename, fsync dir, index line, fsync.
    fn close_segment(&mut self, last_event: u64) -> Result<(), RecordError> {
        let Some((w, partial, first_event)) = self.open.take() else {
            return Ok(());
        };
        let n = w.finish()?;
        File::open(&partial)
            .and_then(|f| f.sync_all())
            .map_err(os(&partial))?;
        let k = self.next_segment;
        let seg = self.names.segment(k);
        std::fs::rename(&partial, &seg).map_err(os(&seg))?;
        fsync_dir(&self.names.dir)?;
        let name = seg
            .file_name()
            .and_then(|s| s.to_str())
            .unwrap_or_default()
            .to_string();
        let line = format!(
            "{k}\t{name}\t{}\t{n}\t{first_event}\t{last_event}\n",
            self.rows
        );
        let index = self.names.index();
        self.index
            .write_all(line.as_bytes())
            .and_then(|_| self.index.sync_data())
            .map_err(os(&index))?;
        self.next_segment += 1;
        self.rows += n as u64;
        self.counters.flushed.fetch_add(n as u64, Ordering::Release);
        self.counters.segments.fetch_add(1, Ordering::Release);
        Ok(())
    }
}

fn run(
    rx: Receiver<Msg>,
    pool: Sender<Vec<Point>>,
    mut w: Worker,
    flush_every: Duration,
) -> Result<RecordSummary, RecordError> {
    let mut error: Option<RecordError> = None;
    let mut last_event = 0u64;
    let mut deadline: Option<Instant> = None;
    let fail = |counters: &Counters, error: &mut Option<RecordError>, e: RecordError| {
        counters.failed.fetch_add(1, Ordering::Relaxed);
        if error.is_none() {
            *error = Some(e);
        }
    };
    loop {
        let msg = match deadline {
            Some(d) => match rx.recv_deadline(d) {
                Ok(m) => Some(m),
                Err(RecvTimeoutError::Timeout) => None,
                Err(RecvTimeoutError::Disconnected) => Some(Msg::Gone),
            },
            None => Some(rx.recv().unwrap_or(Msg::Gone)),
        };
        match msg {
            Some(Msg::Event(rec, buf)) => {
                if error.is_none() {
                    last_event = rec.decision.event_index;
                    if let Err(e) = w.write(&rec, &buf) {
                        fail(&w.counters, &mut error, e);
                    }
                } else {
                    w.counters.failed.fetch_add(1, Ordering::Relaxed);
                }
                let _ = pool.try_send(buf);
            }
            Some(Msg::Flush) | None => {
                if error.is_none() {
                    if let Err(e) = w.close_segment(last_event) {
                        fail(&w.counters, &mut error, e);
                    }
                }
                w.counters.flushes.fetch_add(1, Ordering::Release);
            }
            Some(Msg::Gone) => {
                w.close_segment(last_event)?;
                let stats = w.counters.snapshot();
                return Ok(RecordSummary {
                    path: w.names.path.clone(),
                    events: 0,
                    segments: stats.segments as usize,
                    stats,
                });
            }
            Some(Msg::Finish(report)) => {
                if let Some(e) = error {
                    return Err(e);
                }
                w.close_segment(last_event)?;
                let stats = w.counters.snapshot();
                let mut logs = w.logs.clone();
                logs.push(Log {
                    name: "guvsort-record".into(),
                    lines: vec![format!(
                        "{} events in {} segments; record_dropped {}; written by guvsort {}",
                        stats.flushed,
                        stats.segments,
                        stats.dropped,
                        env!("CARGO_PKG_VERSION")
                    )],
                });
                if let Some(r) = report {
                    logs.push(report_log(&r));
                }
                let segs = segments(&w.names.path)?;
                let events = merge(&segs, &w.names.path, &w.meta, &logs)?;
                remove_segments(&w.names, &segs)?;
                return Ok(RecordSummary {
                    path: w.names.path.clone(),
                    events,
                    segments: segs.len(),
                    stats,
                });
            }
        }
        // Time-based flush also under a steady stream (when `recv_deadline` never
        // times out because messages keep coming).
        if let (Some(d), Some(_), None) = (deadline, &w.open, &error) {
            if Instant::now() >= d {
                if let Err(e) = w.close_segment(last_event) {
                    fail(&w.counters, &mut error, e);
                }
                w.counters.flushes.fetch_add(1, Ordering::Release);
            }
        }
        deadline = match (&w.open, deadline) {
            (Some(_), Some(d)) => Some(d),
            (Some(_), None) => Some(Instant::now() + flush_every),
            (None, _) => None,
        };
    }
}

/// The final population report as a log (pretty JSON, one line per line).
fn report_log(r: &PopulationReport) -> Log {
    let s = serde_json::to_string_pretty(&PopulationSummary::from(r))
        .unwrap_or_else(|e| format!("unserialisable report: {e}"));
    Log {
        name: "guvsort-population".into(),
        lines: s.lines().map(str::to_string).collect(),
    }
}

fn remove_segments(names: &Names, segs: &[PathBuf]) -> Result<(), RecordError> {
    for s in segs {
        std::fs::remove_file(s).map_err(os(s))?;
    }
    let index = names.index();
    std::fs::remove_file(&index).map_err(os(&index))?;
    fsync_dir(&names.dir)
}

/// Merges segment files into one `.rtdc` at `out` (written as `out.partial`, fsync'd,
/// renamed). Returns the number of events.
fn merge(
    segs: &[PathBuf],
    out: &Path,
    meta: &WriteMeta,
    logs: &[Log],
) -> Result<usize, RecordError> {
    let mut meta = meta.clone();
    meta.userdef = USERDEF.iter().map(|s| s.to_string()).collect();
    meta.logs = logs.to_vec();
    let partial = Names::partial(out);
    let mut w = RtdcWriter::create(&partial, &meta)?;
    let mut contour = Vec::new();
    for seg in segs {
        let mut f = RtdcFile::open(seg)?;
        let col = |name: &str| -> Result<Vec<f64>, RecordError> {
            f.feature(name)?.ok_or_else(|| RecordError::Invalid {
                path: seg.clone(),
                why: format!("no feature {name}"),
            })
        };
        let names = [
            "area_um",
            "deform",
            "area_msd",
            "area_cvx",
            "area_ratio",
            "pos_x",
            "pos_y",
            "size_x",
            "size_y",
            "frame",
            "time",
        ];
        let cols = names
            .iter()
            .map(|n| col(n))
            .collect::<Result<Vec<_>, _>>()?;
        let extras = (0..USERDEF.len())
            .map(|k| col(&format!("userdef{k}")))
            .collect::<Result<Vec<_>, _>>()?;
        let mut ex = vec![0.0; USERDEF.len()];
        for i in 0..f.len() {
            f.contour(i, &mut contour)?;
            let c = |k: usize| cols[k][i];
            let shape = Features {
                area_um: c(0),
                deform: c(1),
                area_msd: c(2),
                area_cvx: c(3),
                area_ratio: c(4),
                pos_x: c(5),
                pos_y: c(6),
                size_x: c(7),
                size_y: c(8),
                perimeter_cvx: f64::NAN,
            };
            let ef = EventFeatures {
                shape,
                frame: c(9) as u64,
                time_s: c(10),
            };
            for (k, e) in ex.iter_mut().enumerate() {
                *e = extras[k][i];
            }
            w.push_event(&contour, &ef, &ex)?;
        }
    }
    let n = w.finish()?;
    File::open(&partial)
        .and_then(|f| f.sync_all())
        .map_err(os(&partial))?;
    std::fs::rename(&partial, out).map_err(os(out))?;
    if let Some(d) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
        fsync_dir(d)?;
    }
    Ok(n)
}

impl Recorder {
    /// Starts the recorder thread. Nothing is written until the first event; an
    /// existing index of the same recording (an unrecovered crash) is refused.
    ///
    /// # Errors
    /// [`RecordError::Invalid`] for a path without a file name, `flush_every_events`
    /// or `queue` of 0, more than 0 `userdef` entries in `meta` (the recorder owns
    /// them), or leftover segments of an earlier run at the same path (run
    /// [`recover`] first); [`RecordError::Os`] if the index cannot be created or the
    /// thread not spawned.
    pub fn start(cfg: RecorderConfig) -> Result<Recorder, RecordError> {
        let names = Names::new(&cfg.path)?;
        let invalid = |why: &str| RecordError::Invalid {
            path: cfg.path.clone(),
            why: why.into(),
        };
        if cfg.flush_every_events == 0 || cfg.queue == 0 {
            return Err(invalid("flush_every_events and queue must be at least 1"));
        }
        if !cfg.meta.userdef.is_empty() {
            return Err(invalid("WriteMeta::userdef must be empty: the recorder defines userdef0..8 (record::USERDEF)"));
        }
        let index_path = names.index();
        let mut index = OpenOptions::new()
            .create_new(true)
            .append(true)
            .open(&index_path)
            .map_err(|e| {
                if e.kind() == std::io::ErrorKind::AlreadyExists {
                    RecordError::Invalid {
                        path: index_path.clone(),
                        why: "segments of an earlier recording are left: run record::recover first"
                            .into(),
                    }
                } else {
                    os(&index_path)(e)
                }
            })?;
        index.write_all(b"# guvsort segment index v1: segment\tfile\tfirst_row\tevents\tfirst_event_index\tlast_event_index\n").and_then(|_| index.sync_data()).map_err(os(&index_path))?;
        fsync_dir(&names.dir)?;

        let mut meta = cfg.meta.clone();
        meta.userdef = USERDEF.iter().map(|s| s.to_string()).collect();
        let mut config_lines: Vec<String> = cfg.config_text.lines().map(str::to_string).collect();
        if config_lines.is_empty() {
            config_lines.push("(no configuration given)".into());
        }
        let logs = vec![Log {
            name: "guvsort-config".into(),
            lines: config_lines,
        }];
        let counters = Arc::new(Counters::default());
        let (tx, rx) = bounded(cfg.queue);
        let (pool_tx, pool_rx) = bounded(cfg.queue + 1);
        for _ in 0..=cfg.queue {
            pool_tx
                .try_send(Vec::with_capacity(256))
                .expect("pool sized for its buffers");
        }
        let pool_back = pool_tx.clone();
        let flush_every = cfg.flush_every;
        let flush_every_events = cfg.flush_every_events;
        let c = counters.clone();
        // The writer (rust-hdf5 handles are `!Send`) lives on the thread only.
        let thread = std::thread::Builder::new()
            .name("guvsort-recorder".into())
            .spawn(move || {
                let worker = Worker {
                    names,
                    meta,
                    logs,
                    flush_every_events,
                    counters: c,
                    open: None,
                    next_segment: 0,
                    rows: 0,
                    index,
                };
                run(rx, pool_tx, worker, flush_every)
            })
            .map_err(os(&cfg.path))?;
        Ok(Recorder {
            sender: RecordSender {
                tx,
                pool: pool_rx,
                pool_back,
                counters,
            },
            thread: Some(thread),
        })
    }

    /// A handle for the decision path.
    pub fn sender(&self) -> RecordSender {
        self.sender.clone()
    }

    /// The counters now.
    pub fn stats(&self) -> RecorderStats {
        self.sender.stats()
    }

    /// Closes the open segment, merges all segments into the final file with the
    /// final population report as `logs/guvsort-population`, and removes the segments.
    /// Waits for the queue to drain (not for the decision path: call it at shutdown).
    ///
    /// # Errors
    /// The first write error of the recording, or one of the merge.
    pub fn finish(
        mut self,
        report: Option<&PopulationReport>,
    ) -> Result<RecordSummary, RecordError> {
        let _ = self
            .sender
            .tx
            .send(Msg::Finish(report.map(|r| Box::new(*r))));
        let t = self.thread.take().expect("thread joined only here");
        t.join().map_err(|_| RecordError::Panicked)?
    }
}

impl Drop for Recorder {
    /// Dropping without [`Recorder::finish`] closes the open segment (events so far are
    /// kept as segments; [`recover`] merges them) and leaves no merged file.
    fn drop(&mut self) {
        if let Some(t) = self.thread.take() {
            // The worker closes the open segment once every sender is gone
            // (`Msg::Gone`); the thread is detached, so a flush is asked for now too.
            let _ = self.sender.tx.try_send(Msg::Flush);
            drop(t);
        }
    }
}

pub(crate) fn meta_from_attrs(
    path: &Path,
    attrs: &std::collections::BTreeMap<String, AttrValue>,
) -> Result<WriteMeta, RecordError> {
    let s = |k: &str| match attrs.get(k) {
        Some(AttrValue::Str(v)) => Ok(v.clone()),
        _ => Err(RecordError::Invalid {
            path: path.into(),
            why: format!("attribute {k} missing or not text"),
        }),
    };
    let f = |k: &str| {
        attrs
            .get(k)
            .and_then(AttrValue::as_f64)
            .ok_or_else(|| RecordError::Invalid {
                path: path.into(),
                why: format!("attribute {k} missing or not a number"),
            })
    };
    let mut m = WriteMeta::channel(
        &s("experiment:sample")?,
        f("imaging:pixel size")?,
        f("setup:channel width")?,
        f("setup:flow rate")?,
        &s("setup:medium")?,
        f("setup:temperature")?,
    );
    m.run_index = f("experiment:run index")? as i64;
    m.date = s("experiment:date")?;
    m.time = s("experiment:time")?;
    m.frame_rate_hz = f("imaging:frame rate")?;
    m.roi_size_x = f("imaging:roi size x")? as u32;
    m.roi_size_y = f("imaging:roi size y")? as u32;
    m.roi_position_x = f("imaging:roi position x")? as i64;
    m.roi_position_y = f("imaging:roi position y")? as i64;
    m.flash_device = s("imaging:flash device")?;
    m.flash_duration_us = f("imaging:flash duration")?;
    m.identifier = s("setup:identifier")?;
    m.chip_region = s("setup:chip region")?;
    m.flow_rate_sample_ul_s = f("setup:flow rate sample")?;
    m.flow_rate_sheath_ul_s = f("setup:flow rate sheath")?;
    m.module_composition = s("setup:module composition")?;
    m.software_version = s("setup:software version")?;
    for (k, v) in attrs {
        if let (Some(key), AttrValue::Str(v)) = (k.strip_prefix("user:"), v) {
            if !key.starts_with("userdef") {
                m.user.push((key.to_string(), v.clone()));
            }
        }
    }
    Ok(m)
}

/// Reads the log `logs/<name>` of an `.rtdc` file as the writer stores it (fixed-width,
/// null-padded); `None` if the file or the log cannot be read.
pub fn read_log(path: &Path, name: &str) -> Option<Vec<String>> {
    let f = rust_hdf5::H5File::open(path).ok()?;
    let ds = f.dataset(&format!("logs/{name}")).ok()?;
    let lines = ds.read_strings_lossy().ok()?;
    Some(
        lines
            .into_iter()
            .map(|l| l.trim_end_matches('\0').to_string())
            .collect(),
    )
}

/// After a crash: merges the closed segments of the recording at `path` (the final
/// name) into `path` and removes them and the index. Metadata and the configuration
/// log come from the first segment; there is no final population report. The events
/// of the segment that was open at the crash (`*.partial`) are lost and the file is
/// removed.
///
/// # Errors
/// [`RecordError::Invalid`] if there are no segments; read, write or OS errors naming
/// the file.
pub fn recover(path: impl AsRef<Path>) -> Result<RecordSummary, RecordError> {
    let path = path.as_ref();
    let names = Names::new(path)?;
    let segs = segments(path)?;
    let Some(first) = segs.first() else {
        return Err(RecordError::Invalid {
            path: names.index(),
            why: "no closed segments to recover".into(),
        });
    };
    let meta = meta_from_attrs(first, RtdcFile::open(first)?.attrs())?;
    let mut meta = meta;
    meta.userdef.clear();
    let config = read_log(first, "guvsort-config")
        .unwrap_or_else(|| vec!["(configuration log unreadable)".into()]);
    let logs = vec![
        Log { name: "guvsort-config".into(), lines: config },
        Log { name: "guvsort-record".into(), lines: vec![format!("recovered from {} segments after an unclean stop; events after the last flush are lost", segs.len())] },
    ];
    let events = merge(&segs, path, &meta, &logs)?;
    remove_segments(&names, &segs)?;
    if let Ok(rd) = std::fs::read_dir(&names.dir) {
        let prefix = format!("{}.seg", names.stem);
        for e in rd.flatten() {
            let n = e.file_name();
            let n = n.to_string_lossy();
            if n.starts_with(&prefix) && n.ends_with(".rtdc.partial") {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
    Ok(RecordSummary {
        path: path.to_path_buf(),
        events,
        segments: segs.len(),
        stats: RecorderStats::default(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simulate::{simulate, Scene};
    use guvsort_core::features::FeatureExtractor;
    use guvsort_core::physics::{pixelation_offset, DirectLaw};
    use guvsort_proto::{ContourEvent, ReasonCode, Verdict};

    /// Events of a synthetic mixed scene with plausible decisions.
    fn events(n: usize, seed: u64) -> Vec<(EventRecord, Vec<Point>)> {
        let sim = simulate(Scene::Mixed, n, seed);
        let p = &sim.params;
        let ln_scale = guvsort_core::physics::laws::ln_scale(
            sim.viscosity_mpa_s,
            p.flow_rate_ul_s,
            p.channel_width_um,
        );
        let mut fx = FeatureExtractor::new();
        let mut out = Vec::new();
        for (i, e) in sim.events.iter().enumerate() {
            let Ok(shape) = fx.compute(&e.contour, 0.34) else {
                continue;
            };
            let ce = ContourEvent::new(7, i as u64, 1000 * i as u64, e.frame);
            let d = shape.deform - pixelation_offset(shape.area_um, 0.34);
            let k = DirectLaw::default().ln_k(d, shape.area_um, p.channel_width_um, ln_scale);
            let sort = k.ln_k > 0.0;
            let mut dec = SortDecision::new(
                &ce,
                if sort { Verdict::Sort } else { Verdict::NoSort },
                if sort {
                    ReasonCode::SORT
                } else {
                    ReasonCode::NOT_TARGET
                },
            );
            dec.set_ln_k((!k.censored()).then_some(k.ln_k));
            dec.class = if sort { 2 } else { 1 };
            dec.posterior = 0.9;
            dec.deform_corrected = d as f32;
            dec.flags |= decision_flags::HAS_POSTERIOR | decision_flags::HAS_DEFORM;
            dec.recv_ns = 5_000 + i as u64;
            dec.send_ns = dec.recv_ns + 12_000;
            out.push((
                EventRecord {
                    features: EventFeatures {
                        shape,
                        frame: e.frame,
                        time_s: e.time_s,
                    },
                    decision: dec,
                },
                e.contour.clone(),
            ));
        }
        out
    }

    fn meta() -> WriteMeta {
        WriteMeta::channel("record-test", 0.34, 20.0, 0.08, "CellCarrierB", 23.7)
    }

    /// Waits (bounded) until `f` holds.
    fn wait_until(what: &str, mut f: impl FnMut() -> bool) {
        let t0 = Instant::now();
        while !f() {
            assert!(
                t0.elapsed() < Duration::from_secs(120),
                "timed out waiting for {what}"
            );
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// scripts/check_dclab.py on `path` (the writer's check: `None` and "SKIPPED"
    /// without dclab, a failure under CI).
    fn dclab_check(path: &Path) -> Option<String> {
        crate::rtdc_write::tests::run_dclab_check(path)
    }

    /// Every event, contour and result value comes back from the file.
    fn assert_holds(path: &Path, evs: &[(EventRecord, Vec<Point>)]) {
        let mut f = RtdcFile::open(path).unwrap();
        assert_eq!(f.len(), evs.len(), "{}", path.display());
        let idx = f.feature("userdef7").unwrap().unwrap();
        let area = f.feature("area_um").unwrap().unwrap();
        let lnk = f.feature("userdef0").unwrap().unwrap();
        let reason = f.feature("userdef5").unwrap().unwrap();
        let mut c = Vec::new();
        for (i, (r, contour)) in evs.iter().enumerate() {
            assert_eq!(idx[i], r.decision.event_index as f64);
            assert_eq!(area[i], r.features.shape.area_um);
            let ex = r.extras();
            assert!(lnk[i] == ex[0] || (lnk[i].is_nan() && ex[0].is_nan()));
            assert_eq!(reason[i], r.decision.reason as f64);
            f.contour(i, &mut c).unwrap();
            assert_eq!(&c, contour, "contour of event {i}");
        }
    }

    #[test]
    fn extras_follow_the_documented_mapping() {
        let evs = events(5, 3);
        let (r, _) = &evs[0];
        let ex = r.extras();
        assert_eq!(ex.len(), USERDEF.len());
        assert_eq!(ex[userdef::EVENT_INDEX], r.decision.event_index as f64);
        assert_eq!(ex[userdef::LATENCY_US], 12.0);
        assert_eq!(ex[userdef::CLASS], r.decision.class as f64);
        assert_eq!(ex[userdef::VERDICT], r.decision.verdict as f64);
        assert!((ex[userdef::DEFORM_CORRECTED] - r.decision.deform_corrected as f64).abs() < 1e-12);
        if let Some(l) = r.decision.ln_k() {
            assert_eq!(ex[userdef::LN_K], l);
            assert!((ex[userdef::K] - l.exp()).abs() < 1e-12);
        }
        let mut d = r.decision;
        d.flags = 0;
        d.recv_ns = 0;
        let ex = EventRecord { decision: d, ..*r }.extras();
        assert!(
            ex[userdef::LN_K].is_nan()
                && ex[userdef::POSTERIOR].is_nan()
                && ex[userdef::DEFORM_CORRECTED].is_nan()
                && ex[userdef::LATENCY_US].is_nan()
        );
    }

    /// A clean run: segments merged into one file with the population report; the
    /// segments and the index are gone; dclab opens it.
    #[test]
    fn finish_merges_segments_into_one_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run.rtdc");
        let evs = events(300, 11);
        let mut cfg = RecorderConfig::new(&path, meta(), "[sorter]\ntarget = 2\n");
        cfg.flush_every_events = 64;
        let rec = Recorder::start(cfg).unwrap();
        let tx = rec.sender();
        for (r, c) in &evs {
            // Bounded retry: this test wants every event in the file.
            wait_until("queue space", || tx.try_record(r, c));
        }
        let mut report = PopulationReport::new(7, 3, 99);
        report.events_in = evs.len() as u64;
        report.n_classes = 2;
        let sum = rec.finish(Some(&report)).unwrap();
        assert_eq!(sum.events, evs.len());
        assert_eq!(sum.segments, evs.len().div_ceil(64));
        assert_eq!(sum.stats.flushed, evs.len() as u64);
        assert_holds(&path, &evs);
        let pop = read_log(&path, "guvsort-population").unwrap().join("\n");
        let back: PopulationSummary = serde_json::from_str(&pop).unwrap();
        assert_eq!(back.events_in, evs.len() as u64);
        assert_eq!(
            read_log(&path, "guvsort-config").unwrap(),
            vec!["[sorter]", "target = 2"]
        );
        let left: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(
            left,
            vec![std::ffi::OsString::from("run.rtdc")],
            "segments and index removed"
        );
        let f = RtdcFile::open(&path).unwrap();
        assert_eq!(
            f.attrs().get("user:userdef5"),
            Some(&AttrValue::Str(USERDEF[5].into()))
        );
        if let Some(out) = dclab_check(&path) {
            assert!(out.contains(&format!(": {} events", evs.len())), "{out}");
            assert!(out.contains("userdef7"), "{out}");
        }
    }

    /// Never blocks: what is not queued is counted, and what is queued is written.
    #[test]
    fn a_full_queue_counts_drops() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("drops.rtdc");
        let evs = events(200, 5);
        let mut cfg = RecorderConfig::new(&path, meta(), "");
        cfg.queue = 1;
        let rec = Recorder::start(cfg).unwrap();
        let tx = rec.sender();
        let mut refused = 0u64;
        let mut kept = Vec::new();
        for _ in 0..5 {
            for (r, c) in &evs {
                if tx.try_record(r, c) {
                    kept.push((*r, c.clone()));
                } else {
                    refused += 1;
                }
            }
        }
        println!("queue of 1: {refused} of {} refused", 5 * evs.len());
        let sum = rec.finish(None).unwrap();
        assert_eq!(sum.stats.dropped, refused);
        assert_eq!(sum.events as u64 + refused, 5 * evs.len() as u64);
        assert_holds(&path, &kept);
    }

    /// Pending events reach a closed segment after `flush_every` without a request.
    #[test]
    fn flushes_on_time() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("timed.rtdc");
        let evs = events(8, 9);
        let mut cfg = RecorderConfig::new(&path, meta(), "");
        cfg.flush_every = Duration::from_millis(20);
        let rec = Recorder::start(cfg).unwrap();
        let tx = rec.sender();
        for (r, c) in &evs[..5] {
            wait_until("queue space", || tx.try_record(r, c));
        }
        wait_until("a timed flush", || rec.stats().flushed == 5);
        assert_holds(&segments(&path).unwrap()[0], &evs[..5]);
        assert!(tx.request_flush());
        wait_until("the requested flush", || rec.stats().flushes >= 2);
        assert_eq!(
            rec.stats().segments,
            1,
            "a flush with nothing pending writes no segment"
        );
        let sum = rec.finish(None).unwrap();
        assert_eq!(sum.events, 5);
    }

    #[test]
    fn refuses_leftover_segments_and_bad_config() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.rtdc");
        let mut cfg = RecorderConfig::new(&path, meta(), "");
        cfg.meta.userdef = vec!["mine".into()];
        assert!(Recorder::start(cfg.clone())
            .unwrap_err()
            .to_string()
            .contains("userdef"));
        cfg.meta.userdef.clear();
        let rec = Recorder::start(cfg.clone()).unwrap();
        let e = Recorder::start(cfg).unwrap_err().to_string();
        assert!(e.contains("recover"), "{e}");
        rec.finish(None).unwrap();
        let e = recover(&path).unwrap_err().to_string();
        assert!(e.contains("no closed segments"), "{e}");
    }

    const CHILD_ENV: &str = "GUVSORT_RECORD_ABORT_DIR";

    /// Child half of `a_killed_recorder_leaves_readable_files`: a no-op unless the
    /// parent sets `GUVSORT_RECORD_ABORT_DIR`. Records 250 events with a flush every
    /// 100, waits until all are written (two closed segments, 50 events in the open
    /// one), then aborts: no destructor, no finish.
    #[test]
    fn child_records_then_aborts() {
        let Some(dir) = std::env::var_os(CHILD_ENV) else {
            return;
        };
        let path = Path::new(&dir).join("killed.rtdc");
        let mut cfg = RecorderConfig::new(&path, meta(), "killed = true");
        cfg.flush_every_events = 100;
        cfg.flush_every = Duration::from_secs(3600);
        let rec = Recorder::start(cfg).unwrap();
        let tx = rec.sender();
        for (r, c) in events(300, 21).iter().take(250) {
            wait_until("queue space", || tx.try_record(r, c));
        }
        wait_until("250 written", || rec.stats().written == 250);
        assert_eq!(rec.stats().flushed, 200);
        std::process::abort();
    }

    /// Kill-equivalent: the test binary re-runs itself as a child that aborts in the
    /// middle of a segment. The closed segments open with `RtdcFile` (and dclab) and
    /// hold every event up to the last flush; `recover` merges them.
    #[test]
    fn a_killed_recorder_leaves_readable_files() {
        let dir = tempfile::tempdir().unwrap();
        let exe = std::env::current_exe().unwrap();
        let out = std::process::Command::new(exe)
            .args([
                "record::tests::child_records_then_aborts",
                "--exact",
                "--nocapture",
                "--test-threads=1",
            ])
            .env(CHILD_ENV, dir.path())
            .output()
            .unwrap();
        assert!(
            !out.status.success(),
            "the child must die by abort: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let path = dir.path().join("killed.rtdc");
        assert!(!path.exists(), "no merged file after a kill");
        let evs = events(300, 21);
        let segs = segments(&path).unwrap();
        assert_eq!(segs.len(), 2, "{segs:?}");
        for (k, s) in segs.iter().enumerate() {
            assert_holds(s, &evs[100 * k..100 * (k + 1)]);
        }
        let partial = Names::partial(&Names::new(&path).unwrap().segment(2));
        assert!(
            partial.exists(),
            "the open segment was being written at the kill"
        );
        if let Some(out) = dclab_check(&segs[1]) {
            assert!(out.contains(": 100 events"), "{out}");
        }
        let sum = recover(&path).unwrap();
        assert_eq!((sum.events, sum.segments), (200, 2));
        assert_holds(&path, &evs[..200]);
        assert_eq!(
            read_log(&path, "guvsort-config").unwrap(),
            vec!["killed = true"]
        );
        assert!(!partial.exists() && segments(&path).unwrap().is_empty());
        if let Some(out) = dclab_check(&path) {
            assert!(out.contains(": 200 events"), "{out}");
        }
    }
}
