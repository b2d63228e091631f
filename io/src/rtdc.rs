//! `.rtdc` files (HDF5, as written by Shape-In and dclab): metadata, feature columns,
//! contours — stored, or traced from the stored masks.
//!
//! Offline runs, calibration and the tests read recorded measurements. The layout
//! (dclab's "HDF5 file format"):
//!
//! * root attributes `section:key` — text as scalar strings (UTF-8 or byte strings),
//!   integers, floats, booleans (an HDF5 enum `FALSE`/`TRUE`);
//! * `events/<feature>` — one value per event (any numeric type, bool enums too);
//! * `events/contour/<i>` — the contour of event `i`, N×2 integers (x, y);
//! * `events/mask` — events × height × width, nonzero = inside.
//!
//! `rust-hdf5` reads are type-strict, so every read branches on the stored datatype.
//! Masks are read one HDF5 chunk row at a time and cached (memory bounded by one
//! chunk row, at most [`MASK_CACHE_BYTES`]), so walking a file event by event
//! decompresses each chunk once and never loads the whole mask dataset.
//!
//! Every call into `rust-hdf5` runs under `catch_unwind`: a panic in the crate on a
//! malformed file becomes an [`IoError`], never a crash of the caller (none was seen
//! in `tests/it/real_files.rs`, which reads hundreds of corrupted copies). Truncated
//! files are caught at open by comparing the superblock's end-of-file address with
//! the file length, as libhdf5 does.
//!
//! [`RtdcFile`] is not `Send` (`rust-hdf5` shares its file handle through `Rc`):
//! open the file in the thread that reads it.

use super::chunk::ChunkDecoder;
use super::IoError;
use guvsort_core::geometry::Point;
use guvsort_core::measurement::RawMeta;
use guvsort_core::trace::Tracer;
use rust_hdf5::format::messages::filter::FilterPipeline;
use rust_hdf5::{ByteOrder, DatatypeMessage, H5Dataset, H5File};
use std::collections::BTreeMap;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Upper bound of the mask cache: a chunk row larger than this is read one event at
/// a time instead. Also the largest mask frame accepted (a frame must fit the cache).
pub const MASK_CACHE_BYTES: usize = 32 << 20;

/// Largest read of one dataset, and largest HDF5 chunk of a dataset that is read
/// (`rust-hdf5` allocates every chunk's decompressed image whole, at the size the
/// chunk layout claims). 256 MiB: 33 million events of an `f64` feature, far beyond
/// any RT-DC measurement. A corrupt file can claim any size in a few bytes; without
/// this bound such a claim made the reader allocate it (17 GB from a 4-byte change of
/// a chunk dimension, found by fuzzing `rtdc_open`).
pub const MAX_READ_BYTES: usize = 256 << 20;

/// Refuses to read `elems` values of `ds` (converted to values of `out_size` bytes)
/// if that, or one chunk of the dataset, claims more than [`MAX_READ_BYTES`].
fn check_read_size(ds: &H5Dataset, elems: usize, out_size: usize) -> Result<(), String> {
    check_read_size_chunked(ds, ds.chunk_dims().as_deref(), elems, out_size)
}

/// [`check_read_size`] with the dataset's chunk dimensions already looked up.
fn check_read_size_chunked(
    ds: &H5Dataset,
    chunk: Option<&[usize]>,
    elems: usize,
    out_size: usize,
) -> Result<(), String> {
    let esize = ds.element_size();
    let width = esize.max(out_size);
    match elems.checked_mul(width) {
        Some(b) if b <= MAX_READ_BYTES => {}
        _ => {
            return Err(format!(
                "claims {elems} values of {esize} bytes, more than the {MAX_READ_BYTES} bytes read at once (corrupt file?)"
            ))
        }
    }
    if let Some(chunk) = chunk {
        let bytes = chunk
            .iter()
            .try_fold(esize.max(1), |a, &d| a.checked_mul(d));
        if bytes.is_none_or(|b| b > MAX_READ_BYTES) {
            return Err(format!(
                "chunks of {chunk:?} values of {esize} bytes exceed the {MAX_READ_BYTES} bytes read at once (corrupt file?)"
            ));
        }
    }
    Ok(())
}

/// A root attribute's value.
#[derive(Debug, Clone, PartialEq)]
pub enum AttrValue {
    /// Text (UTF-8 or byte string).
    Str(String),
    /// Integer (any width that fits `i64`).
    Int(i64),
    /// Floating point (f16/f32/f64, widened exactly); also unsigned integers above
    /// `i64::MAX`.
    Float(f64),
    /// An HDF5 enum with members `FALSE`/`TRUE` (h5py's bool).
    Bool(bool),
    /// Anything else (arrays, compound types, unreadable values): a description.
    Other(String),
}

impl AttrValue {
    /// The value as a number, if it is an integer or a float.
    pub fn as_f64(&self) -> Option<f64> {
        match *self {
            AttrValue::Int(i) => Some(i as f64),
            AttrValue::Float(f) => Some(f),
            _ => None,
        }
    }

    fn kind(&self) -> String {
        match self {
            AttrValue::Str(s) => format!("string {s:?}"),
            AttrValue::Int(i) => format!("integer {i}"),
            AttrValue::Float(f) => format!("float {f}"),
            AttrValue::Bool(b) => format!("bool {b}"),
            AttrValue::Other(d) => d.clone(),
        }
    }
}

/// Where [`RtdcFile::contour`] gets its contours.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ContourSource {
    /// Stored contours `events/contour/<i>`.
    Contours,
    /// Traced from `events/mask` (frames of `width` × `height` pixels).
    Masks { width: usize, height: usize },
    /// Neither is stored.
    None,
}

/// Events per job of [`RtdcFile::map_contours`] with stored contours.
const JOB_EVENTS: usize = 64;

/// The stored bytes of one mask chunk: `frames` frames of `height` × `width` bytes.
struct RawMaskChunk {
    stored: Vec<u8>,
    mask: u32,
    pipeline: Arc<FilterPipeline>,
    frames: usize,
    height: usize,
    width: usize,
}

/// One unit of [`RtdcFile::map_contours`]' work: the events from `first` on.
enum Job {
    Contours {
        first: usize,
        raws: Vec<Result<RawContour, IoError>>,
    },
    Masks {
        first: usize,
        count: usize,
        chunk: Result<RawMaskChunk, IoError>,
    },
}

impl Job {
    fn len(&self) -> usize {
        match self {
            Job::Contours { raws, .. } => raws.len(),
            Job::Masks { count, .. } => *count,
        }
    }
}

/// A thread of [`RtdcFile::map_contours`]: its decoders, tracer and buffers.
struct Worker<S> {
    state: S,
    contours: ContourDecoder,
    chunks: ChunkDecoder,
    tracer: Tracer,
    frames: Vec<u8>,
    points: Vec<Point>,
}

impl<S> Worker<S> {
    fn new(state: S) -> Self {
        Worker {
            state,
            contours: ContourDecoder::new(),
            chunks: ChunkDecoder::new(),
            tracer: Tracer::new(),
            frames: Vec::new(),
            points: Vec::new(),
        }
    }

    fn run<T>(
        &mut self,
        path: &Path,
        job: Job,
        f: &impl Fn(&mut S, &[Point]) -> T,
    ) -> (usize, Vec<Result<T, IoError>>) {
        match job {
            Job::Contours { first, raws } => {
                let rs = raws
                    .into_iter()
                    .map(|raw| {
                        self.contours.decode(path, &raw?, &mut self.points)?;
                        Ok(f(&mut self.state, &self.points))
                    })
                    .collect();
                (first, rs)
            }
            Job::Masks {
                first,
                count,
                chunk,
            } => {
                let c = match chunk {
                    Ok(c) => c,
                    Err(e) => {
                        // Every event of the chunk fails with the chunk's error.
                        let msg = e.to_string();
                        let mut rs = vec![Err(e)];
                        rs.extend((1..count).map(|_| {
                            Err(IoError::Dataset {
                                path: path.to_path_buf(),
                                dataset: format!("events/mask[{first}..{}]", first + count),
                                what: msg.clone(),
                            })
                        }));
                        return (first, rs);
                    }
                };
                let frame = c.height * c.width;
                let dec = &mut self.chunks;
                let frames = &mut self.frames;
                let decoded =
                    catch(|| dec.decode(&c.pipeline, &c.stored, c.mask, c.frames * frame, frames))
                        .and_then(|r| r);
                if let Err(what) = decoded {
                    let err = || IoError::Dataset {
                        path: path.to_path_buf(),
                        dataset: format!("events/mask[{first}..{}]", first + count),
                        what: what.clone(),
                    };
                    return (first, (0..count).map(|_| Err(err())).collect());
                }
                let rs = (0..count)
                    .map(|k| {
                        let data = &self.frames[k * frame..(k + 1) * frame];
                        self.tracer
                            .trace(data, c.width, c.height, &mut self.points)
                            .map_err(|e| IoError::Dataset {
                                path: path.to_path_buf(),
                                dataset: format!("events/mask[{}]", first + k),
                                what: e.to_string(),
                            })?;
                        Ok(f(&mut self.state, &self.points))
                    })
                    .collect();
                (first, rs)
            }
        }
    }
}

/// Runs `f`, turning a panic inside it into `Err(message)`.
fn catch<T>(f: impl FnOnce() -> T) -> Result<T, String> {
    catch_unwind(AssertUnwindSafe(f)).map_err(|p| {
        let msg = p
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| p.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "unknown panic".into());
        format!("the HDF5 reader panicked ({msg})")
    })
}

/// A short name of a datatype for error messages: `u16`, `f32`, `string`, …
fn describe(dt: &DatatypeMessage) -> String {
    match dt {
        DatatypeMessage::FixedPoint { size, signed, .. } => {
            format!("{}{}", if *signed { "i" } else { "u" }, size * 8)
        }
        DatatypeMessage::FloatingPoint { size, .. } => format!("f{}", size * 8),
        DatatypeMessage::BitField { size, .. } => format!("bitfield{}", size * 8),
        DatatypeMessage::FixedString { .. } | DatatypeMessage::VarLenString { .. } => {
            "string".into()
        }
        DatatypeMessage::Enum { base, .. } => format!("enum({})", describe(base)),
        DatatypeMessage::Compound { .. } => "compound".into(),
        DatatypeMessage::Array { .. } => "array".into(),
        DatatypeMessage::Opaque { .. } => "opaque".into(),
        DatatypeMessage::VarLenSequence { .. } => "vlen sequence".into(),
        DatatypeMessage::Reference { .. } => "reference".into(),
    }
}

/// Integer-like datatypes and whether they are signed.
fn int_signed(dt: &DatatypeMessage) -> Option<bool> {
    match dt {
        DatatypeMessage::FixedPoint { signed, .. } => Some(*signed),
        DatatypeMessage::BitField { .. } => Some(false),
        DatatypeMessage::Enum { base, .. } => int_signed(base),
        _ => None,
    }
}

fn is_bool_enum(dt: &DatatypeMessage) -> bool {
    match dt {
        DatatypeMessage::Enum { members, .. } => {
            members.len() == 2
                && members.iter().all(|m| {
                    m.name.eq_ignore_ascii_case("false") || m.name.eq_ignore_ascii_case("true")
                })
        }
        _ => false,
    }
}

/// Numeric values of a dataset (or a slice of it) as `f64`.
fn numeric_f64(ds: &H5Dataset, dt: &DatatypeMessage) -> Result<Vec<f64>, String> {
    match dt {
        DatatypeMessage::FloatingPoint { .. } => {
            ds.read_numeric_as::<f64>().map_err(|e| e.to_string())
        }
        _ => match int_signed(dt) {
            Some(true) => ds
                .read_numeric_as::<i64>()
                .map(|v| v.into_iter().map(|x| x as f64).collect())
                .map_err(|e| e.to_string()),
            Some(false) => ds
                .read_numeric_as::<u64>()
                .map(|v| v.into_iter().map(|x| x as f64).collect())
                .map_err(|e| e.to_string()),
            None => Err(format!("expected numbers, found {}", describe(dt))),
        },
    }
}

fn read_attr(file: &H5File, name: &str) -> AttrValue {
    let res: Result<AttrValue, String> = (|| {
        let a = file.attr(name).map_err(|e| e.to_string())?;
        let dt = a.datatype().map_err(|e| e.to_string())?;
        match &dt {
            DatatypeMessage::FixedString { .. } | DatatypeMessage::VarLenString { .. } => a
                .read_string()
                .map(AttrValue::Str)
                .map_err(|e| format!("unreadable string ({e})")),
            DatatypeMessage::FloatingPoint { .. } => {
                let v = a.read_numeric_as::<f64>().map_err(|e| e.to_string())?;
                match v.as_slice() {
                    [x] => Ok(AttrValue::Float(*x)),
                    _ => Ok(AttrValue::Other(format!(
                        "array of {} {}",
                        v.len(),
                        describe(&dt)
                    ))),
                }
            }
            _ if int_signed(&dt).is_some() => {
                let v: Vec<f64>;
                let one = if int_signed(&dt) == Some(true) {
                    let w = a.read_numeric_as::<i64>().map_err(|e| e.to_string())?;
                    v = w.iter().map(|&x| x as f64).collect();
                    w.first().copied().map(AttrValue::Int)
                } else {
                    let w = a.read_numeric_as::<u64>().map_err(|e| e.to_string())?;
                    v = w.iter().map(|&x| x as f64).collect();
                    w.first().map(|&x| {
                        i64::try_from(x)
                            .map(AttrValue::Int)
                            .unwrap_or(AttrValue::Float(x as f64))
                    })
                };
                match (v.len(), one) {
                    (1, Some(AttrValue::Int(i))) if is_bool_enum(&dt) => {
                        Ok(AttrValue::Bool(i != 0))
                    }
                    (1, Some(x)) => Ok(x),
                    _ => Ok(AttrValue::Other(format!(
                        "array of {} {}",
                        v.len(),
                        describe(&dt)
                    ))),
                }
            }
            other => Ok(AttrValue::Other(format!(
                "unsupported type {}",
                describe(other)
            ))),
        }
    })();
    res.unwrap_or_else(|e| AttrValue::Other(format!("unreadable: {e}")))
}

/// Event-wise storage found at open.
#[derive(Debug, Clone)]
struct ScalarFeature {
    len: usize,
}

struct MaskCache {
    ds: H5Dataset,
    n: usize,
    height: usize,
    width: usize,
    /// Events per read (the chunk's first dimension, bounded by MASK_CACHE_BYTES).
    block: usize,
    /// First event in `data`, and how many events it holds.
    first: usize,
    count: usize,
    data: Vec<u8>,
    /// How to decode a stored chunk outside the reader, when each chunk holds whole
    /// frames of `u8` (`block` events of them): Shape-In's and dclab's layout.
    plan: Option<Arc<FilterPipeline>>,
    dec: ChunkDecoder,
}

/// How the stored integers of a chunk are laid out: element size (1, 2, 4 or 8
/// bytes), signedness, byte order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct IntLayout {
    size: usize,
    signed: bool,
    big_endian: bool,
}

impl IntLayout {
    /// The layout of a plain integer datatype (no bit offset or padding), else `None`.
    fn of(dt: &DatatypeMessage) -> Option<IntLayout> {
        match *dt {
            DatatypeMessage::FixedPoint {
                size,
                byte_order,
                signed,
                bit_offset: 0,
                bit_precision,
            } if matches!(size, 1 | 2 | 4 | 8) && bit_precision as u32 == size * 8 => {
                Some(IntLayout {
                    size: size as usize,
                    signed,
                    big_endian: byte_order == ByteOrder::BigEndian,
                })
            }
            _ => None,
        }
    }

    /// Value `k` of `bytes` (which holds at least k + 1 values), widened to `i64`;
    /// unsigned values above `i64::MAX` become `i64::MAX` (they fit no `i32` either).
    #[inline]
    fn get(self, bytes: &[u8], k: usize) -> i64 {
        let b = &bytes[k * self.size..(k + 1) * self.size];
        let mut w = [0u8; 8];
        if self.big_endian {
            w[8 - self.size..].copy_from_slice(b);
            w.reverse();
        } else {
            w[..self.size].copy_from_slice(b);
        }
        let u = u64::from_le_bytes(w);
        if self.signed {
            let shift = 64 - 8 * self.size as u32;
            ((u << shift) as i64) >> shift
        } else {
            i64::try_from(u).unwrap_or(i64::MAX)
        }
    }
}

/// A stored contour as the reader hands it over ([`RtdcFile::raw_contour`]): the
/// stored bytes of its one chunk and how to decode them, or, for layouts the fast
/// path does not take, the points the HDF5 reader decoded. `Send`: it is decoded
/// on any thread ([`ContourDecoder`]).
#[derive(Debug)]
pub struct RawContour {
    index: usize,
    kind: RawKind,
}

#[derive(Debug)]
enum RawKind {
    Chunk {
        stored: Vec<u8>,
        mask: u32,
        points: usize,
        layout: IntLayout,
        pipeline: Arc<FilterPipeline>,
    },
    Points(Vec<Point>),
}

/// Decodes [`RawContour`]s, keeping its buffers from one contour to the next.
#[derive(Debug, Default)]
pub struct ContourDecoder {
    chunk: ChunkDecoder,
    bytes: Vec<u8>,
}

impl ContourDecoder {
    pub fn new() -> Self {
        Self::default()
    }

    /// The points of `raw` into `out` (cleared first).
    ///
    /// # Errors
    /// [`IoError::Dataset`] naming `events/contour/<i>` of `path`: the chunk does not
    /// decode, or a point does not fit `i32`.
    pub fn decode(
        &mut self,
        path: &Path,
        raw: &RawContour,
        out: &mut Vec<Point>,
    ) -> Result<(), IoError> {
        out.clear();
        let r = match &raw.kind {
            RawKind::Points(p) => {
                out.extend_from_slice(p);
                Ok(())
            }
            RawKind::Chunk {
                stored,
                mask,
                points,
                layout,
                pipeline,
            } => {
                let dec = &mut self.chunk;
                let bytes = &mut self.bytes;
                catch(|| dec.decode(pipeline, stored, *mask, points * 2 * layout.size, bytes))
                    .and_then(|r| r)
                    .and_then(|()| {
                        out.reserve(*points);
                        // The common layouts without a per-value check: every
                        // int32 and (u)int16 value fits.
                        let le = !layout.big_endian;
                        match (layout.size, layout.signed) {
                            (4, true) if le => {
                                out.extend(bytes.chunks_exact(8).map(|b| {
                                    Point::new(
                                        i32::from_le_bytes([b[0], b[1], b[2], b[3]]),
                                        i32::from_le_bytes([b[4], b[5], b[6], b[7]]),
                                    )
                                }));
                                return Ok(());
                            }
                            (2, signed) if le => {
                                let v = |b0: u8, b1: u8| {
                                    if signed {
                                        i16::from_le_bytes([b0, b1]) as i32
                                    } else {
                                        u16::from_le_bytes([b0, b1]) as i32
                                    }
                                };
                                out.extend(
                                    bytes
                                        .chunks_exact(4)
                                        .map(|b| Point::new(v(b[0], b[1]), v(b[2], b[3]))),
                                );
                                return Ok(());
                            }
                            _ => {}
                        }
                        for k in 0..*points {
                            let (x, y) = (layout.get(bytes, 2 * k), layout.get(bytes, 2 * k + 1));
                            match (i32::try_from(x), i32::try_from(y)) {
                                (Ok(x), Ok(y)) => out.push(Point::new(x, y)),
                                _ => {
                                    return Err(format!("point {k} = ({x}, {y}) does not fit i32"))
                                }
                            }
                        }
                        Ok(())
                    })
            }
        };
        r.map_err(|what| {
            out.clear();
            IoError::Dataset {
                path: path.to_path_buf(),
                dataset: format!("events/contour/{}", raw.index),
                what,
            }
        })
    }
}

/// An open `.rtdc` file.
///
/// ```no_run
/// use guvsort_io::RtdcFile;
/// let mut f = RtdcFile::open("m.rtdc".as_ref())?;
/// let px = f.meta().pixel_size_um;
/// let mut c = Vec::new();
/// for i in 0..f.len() {
///     f.contour(i, &mut c)?;
/// }
/// let deform = f.feature("deform")?;
/// # Ok::<(), guvsort_io::IoError>(())
/// ```
pub struct RtdcFile {
    path: PathBuf,
    file: H5File,
    attrs: BTreeMap<String, AttrValue>,
    meta: RawMeta,
    len: usize,
    features: BTreeMap<String, ScalarFeature>,
    source: ContourSource,
    mask: Option<MaskCache>,
    tracer: Tracer,
    contour_dec: ContourDecoder,
    /// The last contour filter pipeline seen, shared by the contours that have it.
    pipeline: Option<Arc<FilterPipeline>>,
}

impl std::fmt::Debug for RtdcFile {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RtdcFile")
            .field("path", &self.path)
            .field("len", &self.len)
            .field("source", &self.source)
            .field("meta", &self.meta)
            .finish_non_exhaustive()
    }
}

impl RtdcFile {
    /// Opens `path`, reads the root attributes and checks the event layout.
    ///
    /// The event count is the common length of all 1-D `events/*` datasets, of
    /// `events/mask` (first dimension) and of `events/contour` (number of datasets,
    /// which must be named `0`…`n−1`); they must agree with each other and with
    /// `experiment:event count` where present.
    ///
    /// # Errors
    /// [`IoError::Os`] if the file cannot be opened (missing, permissions),
    /// [`IoError::Hdf5`] if it is not readable HDF5 (not HDF5, truncated),
    /// [`IoError::Dataset`] for a missing `events` group or inconsistent lengths,
    /// [`IoError::Attribute`] if a metadata attribute has the wrong type or
    /// disagrees with the data.
    pub fn open(path: &Path) -> Result<Self, IoError> {
        let p = path.to_path_buf();
        let md = std::fs::metadata(path).map_err(|source| IoError::Os {
            path: p.clone(),
            source,
        })?;
        if !md.is_file() {
            return Err(IoError::Os {
                path: p,
                source: std::io::Error::other("not a regular file"),
            });
        }
        let hdf5 = |what: String| IoError::Hdf5 {
            path: p.clone(),
            what,
        };
        check_not_truncated(path, md.len()).map_err(hdf5)?;
        let file = catch(|| H5File::open(path))
            .map_err(hdf5)?
            .map_err(|e| hdf5(e.to_string()))?;

        let attrs: BTreeMap<String, AttrValue> = catch(|| -> Result<_, String> {
            let names = file.attr_names().map_err(|e| e.to_string())?;
            Ok(names
                .into_iter()
                .map(|n| {
                    let v = read_attr(&file, &n);
                    (n, v)
                })
                .collect())
        })
        .and_then(|r| r)
        .map_err(|e| hdf5(format!("root attributes: {e}")))?;

        let dserr = |dataset: &str, what: String| IoError::Dataset {
            path: p.clone(),
            dataset: dataset.to_string(),
            what,
        };

        // Layout of `events`.
        let layout = catch(|| -> Result<_, IoError> {
            let events = file.root_group().group("events").map_err(|e| {
                dserr(
                    "events",
                    format!("group missing or unreadable ({e}); not an .rtdc file"),
                )
            })?;
            let names = events
                .dataset_names()
                .map_err(|e| dserr("events", e.to_string()))?;
            let groups = events
                .group_names()
                .map_err(|e| dserr("events", e.to_string()))?;
            let mut features = BTreeMap::new();
            let mut lengths: Vec<(String, usize)> = Vec::new();
            let mut mask = None;
            for n in names {
                let full = format!("events/{n}");
                let ds = file
                    .dataset(&full)
                    .map_err(|e| dserr(&full, e.to_string()))?;
                let shape = ds.shape();
                if shape.len() == 1 {
                    lengths.push((full, shape[0]));
                    features.insert(n, ScalarFeature { len: shape[0] });
                } else if n == "mask" {
                    if shape.len() != 3 {
                        return Err(dserr(
                            &full,
                            format!("expected events × height × width, found shape {shape:?}"),
                        ));
                    }
                    lengths.push((full, shape[0]));
                    mask = Some((ds, shape));
                }
            }
            let mut has_contours = false;
            if groups.iter().any(|g| g == "contour") {
                let cg = events
                    .group("contour")
                    .map_err(|e| dserr("events/contour", e.to_string()))?;
                let cn = cg
                    .dataset_names()
                    .map_err(|e| dserr("events/contour", e.to_string()))?;
                let mut idx = Vec::with_capacity(cn.len());
                for n in &cn {
                    idx.push(n.parse::<usize>().map_err(|_| {
                        dserr(
                            "events/contour",
                            format!("dataset name {n:?} is not an event index"),
                        )
                    })?);
                }
                idx.sort_unstable();
                if let Some(pos) = idx.iter().enumerate().position(|(k, &i)| k != i) {
                    return Err(dserr(
                        "events/contour",
                        format!(
                            "contours are not numbered 0…{}: event {pos} is missing",
                            idx.len() - 1
                        ),
                    ));
                }
                if !idx.is_empty() {
                    has_contours = true;
                    lengths.push(("events/contour".into(), idx.len()));
                }
            }
            Ok((features, lengths, mask, has_contours))
        })
        .map_err(hdf5)??;
        let (features, lengths, mask, has_contours) = layout;

        let len = match lengths.first() {
            None => 0,
            Some((_, n0)) => {
                if let Some((name, n)) = lengths.iter().find(|(_, n)| n != n0) {
                    return Err(dserr(
                        name,
                        format!("has {n} events, but {} has {n0}", lengths[0].0),
                    ));
                }
                *n0
            }
        };
        if let Some(v) = attrs.get("experiment:event count") {
            match v {
                AttrValue::Int(c) if *c >= 0 && *c as usize == len => {}
                AttrValue::Int(c) => {
                    return Err(IoError::Attribute {
                        path: p,
                        attribute: "experiment:event count".into(),
                        what: format!("says {c} events, the event datasets hold {len}"),
                    });
                }
                other => {
                    return Err(IoError::Attribute {
                        path: p,
                        attribute: "experiment:event count".into(),
                        what: format!("expected an integer, found {}", other.kind()),
                    });
                }
            }
        }

        let mask = match mask {
            None => None,
            Some((ds, shape)) => {
                let (n, height, width) = (shape[0], shape[1], shape[2]);
                let frame = height
                    .checked_mul(width)
                    .filter(|&f| f > 0)
                    .ok_or_else(|| {
                        dserr(
                            "events/mask",
                            format!("frames of {height} × {width} pixels"),
                        )
                    })?;
                // A frame is read whole (and traced with scratch of its size): a
                // claimed frame beyond the cache is a corrupt file, not a camera.
                let esize = catch(|| ds.element_size()).map_err(hdf5)?;
                if frame
                    .checked_mul(esize.max(1))
                    .is_none_or(|b| b > MASK_CACHE_BYTES)
                {
                    return Err(dserr(
                        "events/mask",
                        format!("frames of {height} × {width} pixels of {esize} bytes exceed the {MASK_CACHE_BYTES} bytes a frame may have (corrupt file?)"),
                    ));
                }
                catch(|| check_read_size(&ds, frame, 1))
                    .and_then(|r| r)
                    .map_err(|e| dserr("events/mask", e))?;
                let chunk = catch(|| ds.chunk_dims()).map_err(hdf5)?;
                let c0 = chunk.as_ref().and_then(|c| c.first().copied()).unwrap_or(1);
                let block = c0.clamp(1, (MASK_CACHE_BYTES / frame).max(1));
                // Chunks of whole u8 frames, `block` events each, are decoded here
                // rather than by the reader (see `chunk`).
                let whole_frames = chunk.as_deref() == Some(&[block, height, width][..]);
                let plan = if whole_frames {
                    catch(|| -> Option<Arc<FilterPipeline>> {
                        let dt = ds.datatype().ok()?;
                        (IntLayout::of(&dt)?.size == 1).then_some(())?;
                        let filters = ds.filters().ok()?;
                        Some(Arc::new(FilterPipeline { filters }))
                    })
                    .map_err(hdf5)?
                } else {
                    None
                };
                Some(MaskCache {
                    ds,
                    n,
                    height,
                    width,
                    block,
                    first: 0,
                    count: 0,
                    data: Vec::new(),
                    plan,
                    dec: ChunkDecoder::new(),
                })
            }
        };
        let source = if has_contours {
            ContourSource::Contours
        } else if let Some(m) = &mask {
            ContourSource::Masks {
                width: m.width,
                height: m.height,
            }
        } else {
            ContourSource::None
        };
        let meta = meta_from_attrs(&p, &attrs)?;
        Ok(RtdcFile {
            path: p,
            file,
            attrs,
            meta,
            len,
            features,
            source,
            mask,
            tracer: Tracer::new(),
            contour_dec: ContourDecoder::new(),
            pipeline: None,
        })
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Measurement metadata from the root attributes.
    pub fn meta(&self) -> &RawMeta {
        &self.meta
    }

    /// All root attributes.
    pub fn attrs(&self) -> &BTreeMap<String, AttrValue> {
        &self.attrs
    }

    /// Number of events.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether the file holds no events.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Where [`contour`](Self::contour) takes contours from (stored contours win).
    pub fn source(&self) -> ContourSource {
        self.source
    }

    /// Names of the scalar features (1-D datasets under `events`), sorted.
    pub fn feature_names(&self) -> Vec<String> {
        self.features.keys().cloned().collect()
    }

    fn ds_err(&self, dataset: impl Into<String>, what: impl Into<String>) -> IoError {
        IoError::Dataset {
            path: self.path.clone(),
            dataset: dataset.into(),
            what: what.into(),
        }
    }

    fn check_index(&self, i: usize) -> Result<(), IoError> {
        if i >= self.len {
            return Err(IoError::EventIndex {
                path: self.path.clone(),
                index: i,
                len: self.len,
            });
        }
        Ok(())
    }

    /// The scalar feature `events/<name>` as `f64` (any numeric type; bool enums
    /// give 0/1), or `None` if the file has no such dataset.
    ///
    /// # Errors
    /// [`IoError::Dataset`] if the dataset is not one-dimensional, not numeric or
    /// unreadable.
    pub fn feature(&self, name: &str) -> Result<Option<Vec<f64>>, IoError> {
        let full = format!("events/{name}");
        let Some(info) = self.features.get(name) else {
            let exists = catch(|| self.file.dataset(&full).map(|d| d.shape()))
                .map_err(|e| self.ds_err(&full, e))?;
            return match exists {
                Ok(shape) => {
                    Err(self.ds_err(&full, format!("not a scalar feature: shape {shape:?}")))
                }
                Err(_) => Ok(None),
            };
        };
        let v = catch(|| -> Result<Vec<f64>, String> {
            let ds = self.file.dataset(&full).map_err(|e| e.to_string())?;
            let dt = ds.datatype().map_err(|e| e.to_string())?;
            check_read_size(&ds, info.len, size_of::<f64>())?;
            numeric_f64(&ds, &dt)
        })
        .and_then(|r| r)
        .map_err(|e| self.ds_err(&full, e))?;
        if v.len() != info.len {
            return Err(self.ds_err(
                &full,
                format!("read {} values, shape says {}", v.len(), info.len),
            ));
        }
        Ok(Some(v))
    }

    /// The contour of event `i` into `out` (cleared first): the stored
    /// `events/contour/<i>` if the file has contours, else the outer boundary traced
    /// from `events/mask[i]` ([`guvsort_core::trace`]).
    ///
    /// # Errors
    /// [`IoError::EventIndex`] for `i ≥ len`, [`IoError::NoContours`] if the file
    /// has neither contours nor masks, [`IoError::Dataset`] if the contour is not
    /// N×2 integers fitting `i32`, unreadable, or the mask is empty.
    pub fn contour(&mut self, i: usize, out: &mut Vec<Point>) -> Result<(), IoError> {
        out.clear();
        self.check_index(i)?;
        match self.source {
            ContourSource::Contours => {
                let raw = self.raw_contour(i)?;
                self.contour_dec.decode(&self.path, &raw, out)
            }
            ContourSource::Masks { width, height } => {
                self.load_mask(i)?;
                let m = self.mask.as_ref().expect("mask source has a mask");
                let frame = width * height;
                let off = (i - m.first) * frame;
                let data = &m.data[off..off + frame];
                self.tracer
                    .trace(data, width, height, out)
                    .map(|_| ())
                    .map_err(|e| IoError::Dataset {
                        path: self.path.clone(),
                        dataset: format!("events/mask[{i}]"),
                        what: e.to_string(),
                    })
            }
            ContourSource::None => Err(IoError::NoContours {
                path: self.path.clone(),
            }),
        }
    }

    /// The mask of event `i` (row-major, height × width, nonzero = inside).
    ///
    /// # Errors
    /// [`IoError::EventIndex`] for `i ≥ len`, [`IoError::Dataset`] if the file has no
    /// `events/mask` or it is unreadable.
    pub fn mask(&mut self, i: usize) -> Result<&[u8], IoError> {
        self.check_index(i)?;
        self.load_mask(i)?;
        let m = self.mask.as_ref().expect("loaded");
        let frame = m.width * m.height;
        let off = (i - m.first) * frame;
        Ok(&m.data[off..off + frame])
    }

    fn load_mask(&mut self, i: usize) -> Result<(), IoError> {
        let path = self.path.clone();
        let Some(m) = self.mask.as_mut() else {
            return Err(IoError::Dataset {
                path,
                dataset: "events/mask".into(),
                what: "the file stores no masks".into(),
            });
        };
        if i >= m.first && i < m.first + m.count {
            return Ok(());
        }
        let first = i - i % m.block;
        let count = m.block.min(m.n - first);
        let (h, w) = (m.height, m.width);
        let ds = &m.ds;
        let data = match m.plan.clone() {
            Some(pipeline) => {
                let mut data = std::mem::take(&mut m.data);
                let dec = &mut m.dec;
                catch(|| -> Result<Vec<u8>, String> {
                    let (stored, mask) = ds
                        .read_chunk_raw_at(&[first / m.block, 0, 0])
                        .map_err(|e| e.to_string())?;
                    dec.decode(&pipeline, &stored, mask, m.block * h * w, &mut data)?;
                    data.truncate(count * h * w);
                    Ok(data)
                })
                .and_then(|r| r)
            }
            None => catch(|| {
                ds.read_numeric_slice_as::<u8>(&[first, 0, 0], &[count, h, w])
                    .map_err(|e| e.to_string())
            })
            .and_then(|r| r),
        }
        .map_err(|e| IoError::Dataset {
            path: path.clone(),
            dataset: format!("events/mask[{first}..{}]", first + count),
            what: e,
        });
        let data = match data {
            Ok(d) => d,
            Err(e) => {
                m.count = 0;
                return Err(e);
            }
        };
        if data.len() != count * h * w {
            m.count = 0;
            return Err(IoError::Dataset {
                path,
                dataset: "events/mask".into(),
                what: format!("read {} bytes, expected {}", data.len(), count * h * w),
            });
        }
        m.data = data;
        m.first = first;
        m.count = count;
        Ok(())
    }

    /// `f(state, contour)` for the contour of every event ([`contour`](Self::contour)),
    /// in event order, with the decoding (Zstd, mask tracing) and `f` spread over
    /// `threads` threads; `init` makes each thread's `state` (a feature extractor).
    /// This thread reads the stored chunks, the only part that needs the HDF5 reader
    /// (not `Send`); `progress(done, total)` runs here as results come in. The
    /// results are those of a serial loop over [`contour`](Self::contour), whatever
    /// `threads` is.
    ///
    /// # Errors
    /// The error of the first event (by index) whose contour cannot be read, as
    /// [`contour`](Self::contour) gives it.
    pub fn map_contours<S, T, I, F>(
        &mut self,
        threads: usize,
        progress: &mut dyn FnMut(usize, usize),
        init: I,
        f: F,
    ) -> Result<Vec<T>, IoError>
    where
        T: Send,
        I: Fn() -> S + Sync,
        F: Fn(&mut S, &[Point]) -> T + Sync,
    {
        let n = self.len;
        let fast_masks = matches!(&self.mask, Some(m) if m.plan.is_some());
        let parallel = threads > 1
            && n >= 2 * JOB_EVENTS
            && (self.source == ContourSource::Contours
                || (matches!(self.source, ContourSource::Masks { .. }) && fast_masks));
        if !parallel {
            let mut state = init();
            let mut c = Vec::new();
            let mut out = Vec::with_capacity(n);
            for i in 0..n {
                self.contour(i, &mut c)?;
                out.push(f(&mut state, &c));
                progress(i + 1, n);
            }
            return Ok(out);
        }
        let path = self.path.clone();
        let mut slots: Vec<Option<Result<T, IoError>>> = (0..n).map(|_| None).collect();
        let mut done = 0usize;
        let (job_tx, job_rx) = crossbeam_channel::bounded::<Job>(2 * threads);
        let (res_tx, res_rx) = crossbeam_channel::unbounded::<(usize, Vec<Result<T, IoError>>)>();
        let mut place = |first: usize, rs: Vec<Result<T, IoError>>, done: &mut usize| {
            *done += rs.len();
            for (k, r) in rs.into_iter().enumerate() {
                slots[first + k] = Some(r);
            }
            progress(*done, n);
        };
        std::thread::scope(|scope| {
            for _ in 0..threads {
                let (job_rx, res_tx) = (job_rx.clone(), res_tx.clone());
                let (init, f, path) = (&init, &f, &path);
                scope.spawn(move || {
                    let mut w = Worker::new(init());
                    for job in job_rx {
                        let r = w.run(path, job, f);
                        if res_tx.send(r).is_err() {
                            break;
                        }
                    }
                });
            }
            drop((job_rx, res_tx));
            let mut first = 0;
            while first < n {
                let job = match self.source {
                    ContourSource::Contours => {
                        let end = (first + JOB_EVENTS).min(n);
                        let raws = (first..end).map(|i| self.raw_contour(i)).collect();
                        Job::Contours { first, raws }
                    }
                    _ => {
                        let m = self.mask.as_ref().expect("a mask source has masks");
                        let count = m.block.min(n - first);
                        let chunk = self.raw_mask_chunk(first);
                        Job::Masks {
                            first,
                            count,
                            chunk,
                        }
                    }
                };
                first += job.len();
                if job_tx.send(job).is_err() {
                    break; // every worker is gone (a panic, which the scope re-raises)
                }
                while let Ok((k, rs)) = res_rx.try_recv() {
                    place(k, rs, &mut done);
                }
            }
            drop(job_tx);
            for (k, rs) in res_rx.iter() {
                place(k, rs, &mut done);
            }
        });
        let mut out = Vec::with_capacity(n);
        for s in slots {
            out.push(s.expect("every event has a result")?);
        }
        Ok(out)
    }

    /// The stored bytes of the mask chunk that holds event `first` (a multiple of
    /// the chunk's events), for a file whose chunks hold whole `u8` frames.
    fn raw_mask_chunk(&self, first: usize) -> Result<RawMaskChunk, IoError> {
        let m = self
            .mask
            .as_ref()
            .expect("only called for files with masks");
        let pipeline = m
            .plan
            .clone()
            .expect("only called for chunks of whole frames");
        let count = m.block.min(m.n - first);
        catch(|| {
            m.ds.read_chunk_raw_at(&[first / m.block, 0, 0])
                .map_err(|e| e.to_string())
        })
        .and_then(|r| r)
        .map(|(stored, mask)| RawMaskChunk {
            stored,
            mask,
            pipeline,
            frames: m.block,
            height: m.height,
            width: m.width,
        })
        .map_err(|what| IoError::Dataset {
            path: self.path.clone(),
            dataset: format!("events/mask[{first}..{}]", first + count),
            what,
        })
    }

    /// The stored contour of event `i` as the reader hands it over: the stored bytes
    /// of its chunk when it is one chunk of plain integers (what Shape-In, dclab and
    /// guvsort write), to be decoded by a [`ContourDecoder`] on any thread; else the
    /// points as the HDF5 reader decodes them.
    ///
    /// # Errors
    /// As [`contour`](Self::contour), for a file with stored contours.
    pub fn raw_contour(&mut self, i: usize) -> Result<RawContour, IoError> {
        self.check_index(i)?;
        if self.source != ContourSource::Contours {
            return Err(self.ds_err("events/contour", "the file stores no contours"));
        }
        let name = format!("events/contour/{i}");
        let file = &self.file;
        let cache = &mut self.pipeline;
        let r = catch(|| -> Result<RawKind, String> {
            let ds = file.dataset(&name).map_err(|e| e.to_string())?;
            let shape = ds.shape();
            let dt = ds.datatype().map_err(|e| e.to_string())?;
            let signed = int_signed(&dt);
            if shape.len() != 2
                || shape[1] != 2
                || shape[0] == 0
                || signed.is_none()
                || is_bool_enum(&dt)
            {
                return Err(format!(
                    "expected N×2 integers, found shape {shape:?} {}",
                    describe(&dt)
                ));
            }
            let chunk = ds.chunk_dims();
            check_read_size_chunked(
                &ds,
                chunk.as_deref(),
                shape[0].saturating_mul(2),
                size_of::<i64>(),
            )?;
            if let (Some(layout), Some(chunk)) = (IntLayout::of(&dt), chunk) {
                if chunk == shape {
                    let filters = ds.filters().map_err(|e| e.to_string())?;
                    let pipeline = match cache {
                        Some(p) if p.filters == filters => p.clone(),
                        _ => cache.insert(Arc::new(FilterPipeline { filters })).clone(),
                    };
                    let (stored, mask) =
                        ds.read_chunk_raw_at(&[0, 0]).map_err(|e| e.to_string())?;
                    return Ok(RawKind::Chunk {
                        stored,
                        mask,
                        points: shape[0],
                        layout,
                        pipeline,
                    });
                }
            }
            let v: Vec<i64> = if signed == Some(true) {
                ds.read_numeric_as::<i64>().map_err(|e| e.to_string())?
            } else {
                ds.read_numeric_as::<u64>()
                    .map_err(|e| e.to_string())?
                    .into_iter()
                    .map(|x| i64::try_from(x).unwrap_or(i64::MAX))
                    .collect()
            };
            if v.len() != shape[0] * 2 {
                return Err(format!(
                    "read {} values, shape {shape:?} needs {}",
                    v.len(),
                    shape[0] * 2
                ));
            }
            let mut out = Vec::with_capacity(shape[0]);
            for (k, xy) in v.chunks_exact(2).enumerate() {
                match (i32::try_from(xy[0]), i32::try_from(xy[1])) {
                    (Ok(x), Ok(y)) => out.push(Point::new(x, y)),
                    _ => {
                        return Err(format!(
                            "point {k} = ({}, {}) does not fit i32",
                            xy[0], xy[1]
                        ))
                    }
                }
            }
            Ok(RawKind::Points(out))
        })
        .and_then(|r| r);
        r.map(|kind| RawContour { index: i, kind })
            .map_err(|e| self.ds_err(name, e))
    }
}

/// HDF5 signature at the start of a superblock.
const SIGNATURE: [u8; 8] = [0x89, b'H', b'D', b'F', b'\r', b'\n', 0x1a, b'\n'];

/// Checks the superblock's end-of-file address against the file length, as libhdf5
/// does on open ("truncated file"). `rust-hdf5` only notices truncation when a read
/// reaches the missing part, so a file cut inside data that is never read (images,
/// fluorescence traces) would otherwise open and read "fine".
///
/// A file without a recognisable superblock passes; `rust-hdf5` then reports it.
fn check_not_truncated(path: &Path, file_len: u64) -> Result<(), String> {
    use std::io::{Read, Seek, SeekFrom};
    let mut f = std::fs::File::open(path).map_err(|e| e.to_string())?;
    // The superblock is at 0, 512, 1024, 2048, … (after a user block).
    let mut pos = 0u64;
    while pos + 64 <= file_len {
        let mut buf = [0u8; 64];
        f.seek(SeekFrom::Start(pos))
            .and_then(|_| f.read_exact(&mut buf))
            .map_err(|e| e.to_string())?;
        if buf[..8] == SIGNATURE {
            let (o, addrs) = match buf[8] {
                0 => (buf[13] as usize, 24),
                1 => (buf[13] as usize, 28),
                2 | 3 => (buf[9] as usize, 12),
                v => return Err(format!("unknown superblock version {v}")),
            };
            if !matches!(o, 2 | 4 | 8) || addrs + 3 * o > buf.len() {
                return Err(format!("superblock: invalid size of offsets {o}"));
            }
            let addr = |k: usize| {
                buf[addrs + k * o..addrs + (k + 1) * o]
                    .iter()
                    .rev()
                    .fold(0u64, |a, &b| (a << 8) | b as u64)
            };
            let base = addr(0);
            let eof = addr(2);
            let end = base.saturating_add(eof);
            if end > file_len {
                return Err(format!("file is truncated: its superblock says it ends at byte {end}, the file has {file_len} bytes"));
            }
            return Ok(());
        }
        pos = if pos == 0 { 512 } else { pos * 2 };
    }
    Ok(())
}

fn meta_from_attrs(path: &Path, attrs: &BTreeMap<String, AttrValue>) -> Result<RawMeta, IoError> {
    let err = |a: &str, v: &AttrValue, want: &str| IoError::Attribute {
        path: path.to_path_buf(),
        attribute: a.into(),
        what: format!("expected {want}, found {}", v.kind()),
    };
    let num = |a: &str| -> Result<Option<f64>, IoError> {
        match attrs.get(a) {
            None => Ok(None),
            Some(v) => v.as_f64().map(Some).ok_or_else(|| err(a, v, "a number")),
        }
    };
    let text = |a: &str| -> Result<Option<String>, IoError> {
        match attrs.get(a) {
            None => Ok(None),
            Some(AttrValue::Str(s)) => Ok(Some(s.clone())),
            Some(v) => Err(err(a, v, "text")),
        }
    };
    Ok(RawMeta {
        pixel_size_um: num("imaging:pixel size")?,
        flow_rate_ul_s: num("setup:flow rate")?,
        channel_width_um: num("setup:channel width")?,
        medium: text("setup:medium")?,
        temperature_c: num("setup:temperature")?,
        viscosity_mpa_s: num("setup:viscosity")?,
        chip_region: text("setup:chip region")?,
        frame_rate_hz: num("imaging:frame rate")?,
        sample: text("experiment:sample")?,
    })
}

#[cfg(test)]
mod tests {
    //! Synthetic files written with `rust-hdf5`, for the layouts the two real files
    //! do not cover (int32 contours, bool features, byte strings, broken layouts).
    use super::*;
    use rust_hdf5::types::HBool;

    struct Spec {
        n: usize,
        event_count: Option<i64>,
        contours: Option<Vec<Vec<[i32; 2]>>>,
        float_contour_at: Option<usize>,
        masks: Option<(usize, usize, Vec<u8>, usize)>, // height, width, data, chunk events
        deform_len: usize,
    }

    fn spec(n: usize) -> Spec {
        Spec {
            n,
            event_count: Some(n as i64),
            contours: None,
            float_contour_at: None,
            masks: None,
            deform_len: n,
        }
    }

    fn write(dir: &tempfile::TempDir, name: &str, s: &Spec) -> PathBuf {
        let p = dir.path().join(name);
        let file = H5File::create(&p).unwrap();
        file.set_attr_numeric("imaging:pixel size", &0.34f64)
            .unwrap();
        file.set_attr_numeric("setup:flow rate", &0.04f64).unwrap();
        file.set_attr_numeric("setup:channel width", &30i64)
            .unwrap();
        file.set_attr_numeric("setup:temperature", &23.5f32)
            .unwrap();
        file.set_attr_string("setup:medium", "CellCarrierB")
            .unwrap();
        // A byte string, as h5py writes numpy.bytes_.
        let text = b"guv batch 3";
        file.set_attr_typed(
            "experiment:sample",
            DatatypeMessage::fixed_string(text.len() as u32),
            text.to_vec(),
        )
        .unwrap();
        file.set_attr_numeric("online_contour:no absdiff", &HBool(1))
            .unwrap();
        if let Some(c) = s.event_count {
            file.set_attr_numeric("experiment:event count", &c).unwrap();
        }
        let ev = file.create_group("events").unwrap();
        let deform: Vec<f32> = (0..s.deform_len).map(|i| 0.01 * i as f32).collect();
        ev.new_dataset::<f32>()
            .shape([s.deform_len])
            .create("deform")
            .unwrap()
            .write_raw(&deform)
            .unwrap();
        let flags: Vec<HBool> = (0..s.n).map(|i| HBool((i % 2) as u8)).collect();
        ev.new_dataset::<HBool>()
            .shape([s.n])
            .create("userdef_flag")
            .unwrap()
            .write_raw(&flags)
            .unwrap();
        let idx: Vec<u16> = (0..s.n as u16).collect();
        ev.new_dataset::<u16>()
            .shape([s.n])
            .create("index")
            .unwrap()
            .write_raw(&idx)
            .unwrap();
        if let Some(cs) = &s.contours {
            let cg = ev.create_group("contour").unwrap();
            for (i, c) in cs.iter().enumerate() {
                if s.float_contour_at == Some(i) {
                    let v: Vec<f32> = c.iter().flat_map(|p| [p[0] as f32, p[1] as f32]).collect();
                    cg.new_dataset::<f32>()
                        .shape([c.len(), 2])
                        .create(&i.to_string())
                        .unwrap()
                        .write_raw(&v)
                        .unwrap();
                } else {
                    let v: Vec<i32> = c.iter().flat_map(|p| [p[0], p[1]]).collect();
                    cg.new_dataset::<i32>()
                        .shape([c.len(), 2])
                        .create(&i.to_string())
                        .unwrap()
                        .write_raw(&v)
                        .unwrap();
                }
            }
        }
        if let Some((h, w, data, chunk)) = &s.masks {
            ev.new_dataset::<u8>()
                .shape([s.n, *h, *w])
                .chunk(&[*chunk, *h, *w])
                .deflate(4)
                .create("mask")
                .unwrap()
                .write_raw(data)
                .unwrap();
        }
        file.close().unwrap();
        p
    }

    fn square(x0: i32, y0: i32, k: i32) -> Vec<[i32; 2]> {
        // Corners and edge pixels of a k×k square, counter-clockwise on screen.
        let mut v = Vec::new();
        for y in 0..k {
            v.push([x0, y0 + y]);
        }
        for x in 1..k {
            v.push([x0 + x, y0 + k - 1]);
        }
        for y in (0..k - 1).rev() {
            v.push([x0 + k - 1, y0 + y]);
        }
        for x in (1..k - 1).rev() {
            v.push([x0 + x, y0]);
        }
        v
    }

    #[test]
    fn int32_contours_bool_features_byte_strings() {
        let dir = tempfile::tempdir().unwrap();
        let mut s = spec(3);
        s.contours = Some(vec![
            square(2, 3, 4),
            square(-5, 100_000, 2),
            square(0, 0, 6),
        ]);
        let p = write(&dir, "a.rtdc", &s);
        let mut f = RtdcFile::open(&p).unwrap();
        assert_eq!(f.len(), 3);
        assert_eq!(f.source(), ContourSource::Contours);
        let m = f.meta();
        assert_eq!(
            m.channel_width_um,
            Some(30.0),
            "integer attribute read as a number"
        );
        assert_eq!(m.temperature_c, Some(23.5));
        assert_eq!(m.medium.as_deref(), Some("CellCarrierB"));
        assert_eq!(m.sample.as_deref(), Some("guv batch 3"));
        assert_eq!(
            f.attrs()["online_contour:no absdiff"],
            AttrValue::Bool(true)
        );
        assert_eq!(
            f.feature("userdef_flag").unwrap(),
            Some(vec![0.0, 1.0, 0.0])
        );
        assert_eq!(f.feature("index").unwrap(), Some(vec![0.0, 1.0, 2.0]));
        assert_eq!(f.feature("deform").unwrap().unwrap()[2], 0.02f32 as f64);
        assert_eq!(f.feature_names(), ["deform", "index", "userdef_flag"]);
        let mut c = Vec::new();
        f.contour(1, &mut c).unwrap();
        assert_eq!(
            c,
            square(-5, 100_000, 2)
                .iter()
                .map(|p| Point::new(p[0], p[1]))
                .collect::<Vec<_>>()
        );
        f.contour(0, &mut c).unwrap();
        assert_eq!(c.len(), 12);
        assert_eq!(guvsort_core::geometry::shoelace_area(&c), 9.0);
        let e = f.mask(0).unwrap_err();
        assert!(
            e.to_string()
                .contains("dataset events/mask: the file stores no masks"),
            "{e}"
        );
    }

    #[test]
    fn float_contour_is_an_error_naming_dataset_shape_and_type() {
        let dir = tempfile::tempdir().unwrap();
        let mut s = spec(2);
        s.contours = Some(vec![square(0, 0, 3), square(0, 0, 3)]);
        s.float_contour_at = Some(1);
        let p = write(&dir, "f.rtdc", &s);
        let mut f = RtdcFile::open(&p).unwrap();
        let mut c = vec![Point::new(1, 1)];
        f.contour(0, &mut c).unwrap();
        let e = f.contour(1, &mut c).unwrap_err();
        assert!(c.is_empty());
        let msg = e.to_string();
        assert!(
            msg.contains(
                "f.rtdc: dataset events/contour/1: expected N×2 integers, found shape [8, 2] f32"
            ),
            "{msg}"
        );
    }

    #[test]
    fn inconsistent_lengths_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        let mut s = spec(3);
        s.event_count = Some(5);
        let e = RtdcFile::open(&write(&dir, "c.rtdc", &s)).unwrap_err();
        assert!(
            matches!(e, IoError::Attribute { ref attribute, .. } if attribute == "experiment:event count"),
            "{e}"
        );
        assert!(
            e.to_string()
                .contains("says 5 events, the event datasets hold 3"),
            "{e}"
        );
        let mut s = spec(3);
        s.deform_len = 2;
        let e = RtdcFile::open(&write(&dir, "d.rtdc", &s)).unwrap_err();
        assert!(
            e.to_string().contains("events/")
                && e.to_string()
                    .contains("has 3 events, but events/deform has 2"),
            "{e}"
        );
        let mut s = spec(3);
        s.contours = Some(vec![square(0, 0, 3); 2]);
        let e = RtdcFile::open(&write(&dir, "e.rtdc", &s)).unwrap_err();
        assert!(e.to_string().contains("events/contour"), "{e}");
    }

    #[test]
    fn no_contours_no_masks() {
        let dir = tempfile::tempdir().unwrap();
        let mut f = RtdcFile::open(&write(&dir, "n.rtdc", &spec(2))).unwrap();
        assert_eq!(f.source(), ContourSource::None);
        let mut c = Vec::new();
        assert!(matches!(
            f.contour(0, &mut c),
            Err(IoError::NoContours { .. })
        ));
    }

    #[test]
    fn masks_are_read_chunk_row_wise_and_traced() {
        // 7 events of 5×6 frames, chunks of 3 events: a k×k square at (k, 1) in
        // event k (k = 0 leaves the frame empty).
        let (n, h, w) = (7usize, 5usize, 9usize);
        let mut data = vec![0u8; n * h * w];
        for k in 1..n {
            let side = 1 + k % 4;
            for y in 0..side {
                for x in 0..side {
                    data[k * h * w + (1 + y) * w + (k.min(4) + x)] = 255;
                }
            }
        }
        let dir = tempfile::tempdir().unwrap();
        let mut s = spec(n);
        s.masks = Some((h, w, data.clone(), 3));
        let mut f = RtdcFile::open(&write(&dir, "m.rtdc", &s)).unwrap();
        assert_eq!(
            f.source(),
            ContourSource::Masks {
                width: w,
                height: h
            }
        );
        assert_eq!(f.mask.as_ref().unwrap().block, 3);
        let mut c = Vec::new();
        for k in [5, 1, 6, 2, 4, 3] {
            assert_eq!(
                f.mask(k).unwrap(),
                &data[k * h * w..(k + 1) * h * w],
                "event {k}"
            );
            f.contour(k, &mut c).unwrap();
            let side = (1 + k % 4) as f64;
            assert_eq!(
                guvsort_core::geometry::shoelace_area(&c),
                (side - 1.0) * (side - 1.0),
                "event {k}"
            );
            let cached = f.mask.as_ref().unwrap();
            assert!(cached.first <= k && k < cached.first + cached.count && cached.count <= 3);
        }
        let e = f.contour(0, &mut c).unwrap_err();
        assert!(
            e.to_string()
                .contains("dataset events/mask[0]: mask is empty"),
            "{e}"
        );
    }

    /// Claimed sizes that no camera or measurement has, in a file of a few kB
    /// (chunked datasets without written chunks): refused with an error naming the
    /// dataset instead of allocating them (the fuzzer's `rtdc_open` found a 17 GB
    /// allocation from a 4-byte change; see tests/it/fuzz_regressions.rs).
    #[test]
    fn huge_claimed_sizes_are_errors_not_allocations() {
        let dir = tempfile::tempdir().unwrap();
        // A 2^26-event feature: 512 MiB as f64.
        let p = dir.path().join("big_feature.rtdc");
        let file = H5File::create(&p).unwrap();
        let ev = file.create_group("events").unwrap();
        ev.new_dataset::<f32>()
            .shape([1usize << 26])
            .chunk(&[1 << 20])
            .create("deform")
            .unwrap();
        file.close().unwrap();
        assert!(std::fs::metadata(&p).unwrap().len() < 1 << 20);
        let f = RtdcFile::open(&p).unwrap();
        assert_eq!(f.len(), 1 << 26);
        let e = f
            .feature("deform")
            .expect_err("a 512 MiB read is refused")
            .to_string();
        assert!(
            e.contains("dataset events/deform: claims 67108864 values of 4 bytes, more than the 268435456 bytes read at once"),
            "{e}"
        );
        // 8192 × 8192 mask frames: 64 MiB each.
        let p = dir.path().join("big_frame.rtdc");
        let file = H5File::create(&p).unwrap();
        let ev = file.create_group("events").unwrap();
        ev.new_dataset::<u8>()
            .shape([2, 8192, 8192])
            .chunk(&[1, 64, 64])
            .create("mask")
            .unwrap();
        file.close().unwrap();
        let e = RtdcFile::open(&p).unwrap_err().to_string();
        assert!(
            e.contains("dataset events/mask: frames of 8192 × 8192 pixels of 1 bytes exceed the 33554432 bytes"),
            "{e}"
        );
    }

    #[test]
    fn superblock_truncation_check() {
        let dir = tempfile::tempdir().unwrap();
        let p = write(&dir, "t.rtdc", &spec(2));
        let len = std::fs::metadata(&p).unwrap().len();
        assert_eq!(check_not_truncated(&p, len), Ok(()));
        let bytes = std::fs::read(&p).unwrap();
        std::fs::write(&p, &bytes[..bytes.len() - 1]).unwrap();
        let e = check_not_truncated(&p, len - 1).unwrap_err();
        assert!(e.contains(&format!("ends at byte {len}")), "{e}");
    }
}
