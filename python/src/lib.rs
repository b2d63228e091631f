//! The Python module `guvsort`: the batch analysis of `guvsort analyze` and the
//! Shape-In features, as Python functions (README.md of this folder).
//!
//! - `analyze(path, *, per_event=False, **options) -> dict`: the dict is the JSON of
//!   `guvsort analyze FILE --json` (the [`Analysis`]'s `Serialize`, parsed by Python's
//!   `json`, so every number is the one the command prints); `per_event=True` adds
//!   `"per_event"`, a dict of numpy arrays. The options are the command's flags with
//!   underscores, by construction: the keywords are parsed by the command's own clap
//!   definition ([`AnalyzeArgs`]), with its defaults and value parsers, and the file is
//!   analysed by the same [`guvsort::io::load::analyze_file`].
//! - `features(contour, pixel_size) -> dict`: [`FeatureExtractor::compute`].
//!
//! Errors: `GuvsortError` (`file`, `field`, `exit_code` = the command's exit code) and
//! its subclasses `ReadError` (3), `MetadataError` (3, also `option`) and
//! `NoEventsError` (4, also `analysis`, the partial result); a bad keyword is a
//! `TypeError`, a bad value a `ValueError`, each naming the option and the value.
//!
//! numpy is used through its Python API (`numpy.frombuffer` over a `bytearray`), not
//! the `numpy` crate: that keeps the wheel free of a second binding layer and builds
//! faster; the arrays are ordinary writable numpy arrays either way.

use clap::{ArgAction, Args, FromArgMatches};
use guvsort::analysis::{Analysis, AnalysisError, EventResult};
use guvsort::features::FeatureExtractor;
use guvsort::geometry::Point;
use guvsort::io::load::{analyze_file, FileError};
use guvsort::io::IoError;
use guvsort::measurement::MetaError;
use guvsort::options::AnalyzeArgs;
use pyo3::create_exception;
use pyo3::exceptions::{PyException, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyByteArray, PyDict, PyList, PyTuple};
use pyo3::PyTypeInfo;
use std::ffi::OsString;
use std::path::{Path, PathBuf};

create_exception!(
    guvsort,
    GuvsortError,
    PyException,
    "Base of guvsort's errors. Attributes: `file` (the path, str), `field` (the dataset, \
     attribute or column at fault, or None), `exit_code` (what `guvsort analyze` exits with \
     on the same input: 1 failure, 3 bad input, 4 no event passed the filters)."
);
create_exception!(
    guvsort,
    ReadError,
    GuvsortError,
    "The file cannot be read: missing, not HDF5, truncated, no contours, a bad table \
     (`exit_code` 3). `field` names the dataset, attribute or column when one is at fault."
);
create_exception!(
    guvsort,
    MetadataError,
    GuvsortError,
    "A metadata item is missing or invalid (`exit_code` 3): `field` is the file attribute \
     (e.g. 'setup:flow rate'), `option` the keyword of analyze() that gives it."
);
create_exception!(
    guvsort,
    NoEventsError,
    GuvsortError,
    "No event passed the filters (`exit_code` 4, where `guvsort analyze FILE` prints no \
     JSON). `analysis` is the partial result: the analysis dict without populations or \
     mixture (`events` counts why each was rejected), with `per_event` when asked for — \
     what a series' JSON (`guvsort analyze A B --json`) holds for the file."
);

/// The `analyze` flags that are not options of `guvsort.analyze`, and why.
const NOT_OPTIONS: [(&str, &str); 7] = [
    ("files", "the file is analyze()'s first argument"),
    (
        "summary",
        "the CLI's --summary writes a series' table; call analyze() per file",
    ),
    (
        "jobs",
        "the CLI's --jobs sets a series' parallelism; call analyze() per file",
    ),
    (
        "json",
        "analyze() always returns the JSON's content, as a dict",
    ),
    (
        "events",
        "the CLI's --events writes the per-event table; pass per_event=True for it as numpy arrays",
    ),
    ("plot", "the CLI's --plot writes an SVG figure"),
    ("export", "the CLI's --export writes an .rtdc file"),
];

/// The command's arguments, from the same clap definition as `guvsort analyze`.
fn analyze_command() -> clap::Command {
    AnalyzeArgs::augment_args(clap::Command::new("analyze").no_binary_name(true))
}

/// Python keyword of a flag: `--max-area-ratio` → `max_area_ratio`.
fn keyword(long: &str) -> String {
    long.replace('-', "_")
}

/// The flags of `guvsort analyze` that are keywords of `guvsort.analyze` (long names).
fn option_longs(cmd: &clap::Command) -> Vec<String> {
    cmd.get_arguments()
        .filter_map(|a| a.get_long())
        .filter(|l| !NOT_OPTIONS.iter().any(|(n, _)| n == l) && *l != "help")
        .map(str::to_string)
        .collect()
}

/// `msg` with every `--flag` of the command written as its keyword, for messages the
/// library words for the command line (metadata and filter errors).
fn pythonize(cmd: &clap::Command, msg: &str) -> String {
    let mut longs = option_longs(cmd);
    // Longest first, so that no flag is replaced inside a longer one.
    longs.sort_by_key(|l| std::cmp::Reverse(l.len()));
    let mut out = msg.to_string();
    for l in &longs {
        out = out.replace(&format!("--{l}"), &keyword(l));
    }
    out
}

fn unknown_keyword(cmd: &clap::Command, key: &str) -> PyErr {
    let why = NOT_OPTIONS
        .iter()
        .find(|(n, _)| keyword(n) == key)
        .map(|(_, why)| why.to_string())
        .unwrap_or_else(|| {
            let names: Vec<String> = option_longs(cmd).iter().map(|l| keyword(l)).collect();
            format!("the options are per_event, {}", names.join(", "))
        });
    PyTypeError::new_err(format!(
        "analyze() got an unexpected keyword argument '{key}': {why}"
    ))
}

/// The text of a clap value error without clap's framing ("error: …", usage lines).
fn clap_reason(e: &clap::Error) -> String {
    if let Some(src) = std::error::Error::source(e) {
        return src.to_string();
    }
    let s = e.to_string();
    let first = s.lines().next().unwrap_or_default();
    first.strip_prefix("error: ").unwrap_or(first).to_string()
}

/// Turns `analyze()`'s keywords into the command's arguments and parses them with its
/// clap definition: the same names, defaults and value checks as `guvsort analyze`.
/// `None` is "not given" (the file's metadata, the command's default).
fn parse_options(path: &Path, options: Option<&Bound<'_, PyDict>>) -> PyResult<AnalyzeArgs> {
    let cmd = analyze_command();
    let longs = option_longs(&cmd);
    let mut argv: Vec<OsString> = Vec::new();
    // (long, keyword, Python repr of the value), to name them in a value error.
    let mut given: Vec<(String, String, String)> = Vec::new();
    for (k, v) in options.into_iter().flat_map(|d| d.iter()) {
        let key: String = k.extract()?;
        let Some(long) = longs.iter().find(|l| keyword(l) == key) else {
            return Err(unknown_keyword(&cmd, &key));
        };
        if v.is_none() {
            continue;
        }
        let shown = v.repr()?.to_string();
        let arg = cmd
            .get_arguments()
            .find(|a| a.get_long() == Some(long.as_str()))
            .expect("an option is an argument of the command");
        if matches!(arg.get_action(), ArgAction::SetTrue) {
            let Ok(b) = v.cast::<PyBool>() else {
                return Err(PyValueError::new_err(format!(
                    "analyze(): {key}={shown} is not valid: {key} is True or False"
                )));
            };
            if b.is_true() {
                argv.push(format!("--{long}").into());
            }
        } else {
            if v.is_instance_of::<PyBool>() {
                return Err(PyValueError::new_err(format!(
                    "analyze(): {key}={shown} is not valid: {key} takes a value, not True or False"
                )));
            }
            // `--flag=value`, so that a negative number is not read as a flag.
            argv.push(format!("--{long}={}", v.str()?).into());
        }
        given.push((long.clone(), key, shown));
    }
    argv.push("--".into());
    argv.push(path.as_os_str().to_owned());
    let bad_value = |e: clap::Error| {
        // The failing argument, as clap names it: "--components <COMPONENTS>".
        let arg = match e.get(clap::error::ContextKind::InvalidArg) {
            Some(clap::error::ContextValue::String(s)) => s.clone(),
            _ => String::new(),
        };
        let long = arg
            .trim_start_matches('-')
            .split(['=', ' '])
            .next()
            .unwrap_or_default()
            .to_string();
        match given.iter().find(|(l, _, _)| *l == long) {
            Some((_, key, shown)) => PyValueError::new_err(format!(
                "analyze(): {key}={shown} is not valid: {}",
                clap_reason(&e)
            )),
            None => PyValueError::new_err(format!("analyze(): {}", clap_reason(&e))),
        }
    };
    let matches = cmd.try_get_matches_from(argv).map_err(bad_value)?;
    AnalyzeArgs::from_arg_matches(&matches).map_err(bad_value)
}

/// A Python object from JSON text (`json.loads`: key order and every float as written).
fn from_json<'py>(py: Python<'py>, text: &str) -> PyResult<Bound<'py, PyAny>> {
    py.import("json")?.call_method1("loads", (text,))
}

fn to_json(v: &impl serde::Serialize) -> PyResult<String> {
    serde_json::to_string(v).map_err(|e| GuvsortError::new_err(format!("serialising: {e}")))
}

/// A numpy array of `dtype` over the native-endian bytes of `values`.
fn array<'py, const N: usize>(
    np: &Bound<'py, PyModule>,
    dtype: &str,
    values: impl Iterator<Item = [u8; N]>,
) -> PyResult<Bound<'py, PyAny>> {
    let bytes: Vec<u8> = values.flatten().collect();
    let buf = PyByteArray::new(np.py(), &bytes);
    np.call_method1("frombuffer", (buf, np.getattr(dtype)?))
}

/// The per-event results as numpy arrays, one per column of `analyze --events`
/// (plus `ln_k` and `contour_error`). Missing values: NaN in float arrays, -1 in
/// `class`, "" in the text arrays.
fn per_event_arrays<'py>(py: Python<'py>, rows: &[EventResult]) -> PyResult<Bound<'py, PyDict>> {
    let np = py.import("numpy")?;
    let d = PyDict::new(py);
    let f64s = |f: &dyn Fn(&EventResult) -> Option<f64>| {
        array(
            &np,
            "float64",
            rows.iter().map(|r| f(r).unwrap_or(f64::NAN).to_ne_bytes()),
        )
    };
    let i64s = |f: &dyn Fn(&EventResult) -> i64| {
        array(&np, "int64", rows.iter().map(|r| f(r).to_ne_bytes()))
    };
    let texts = |f: &dyn Fn(&EventResult) -> String| -> PyResult<Bound<'py, PyAny>> {
        let list = PyList::new(py, rows.iter().map(f))?;
        np.call_method1("array", (list, np.getattr("str_")?))
    };
    d.set_item("index", i64s(&|r| r.index as i64)?)?;
    d.set_item("area_um", f64s(&|r| r.measured.map(|m| m.area_um))?)?;
    d.set_item("deform", f64s(&|r| r.measured.map(|m| m.deform))?)?;
    d.set_item("deform_corrected", f64s(&|r| r.deform_corrected)?)?;
    d.set_item(
        "area_ratio",
        f64s(&|r| r.measured.and_then(|m| m.area_ratio))?,
    )?;
    d.set_item("area_msd", f64s(&|r| r.measured.and_then(|m| m.area_msd))?)?;
    d.set_item("pos_x", f64s(&|r| r.measured.and_then(|m| m.pos_x))?)?;
    d.set_item("size_x", f64s(&|r| r.measured.and_then(|m| m.size_x))?)?;
    d.set_item("ln_k", f64s(&|r| r.ln_k)?)?;
    d.set_item("k_direct", f64s(&|r| r.ln_k.map(f64::exp))?)?;
    d.set_item("class", i64s(&|r| r.class.map_or(-1, |c| c as i64))?)?;
    d.set_item("posterior", f64s(&|r| r.posterior)?)?;
    d.set_item("flags", i64s(&|r| i64::from(r.flags.0))?)?;
    d.set_item(
        "reject",
        texts(&|r| r.reject.map_or(String::new(), |x| x.name().to_string()))?,
    )?;
    d.set_item(
        "contour_error",
        texts(&|r| r.contour_error.clone().unwrap_or_default())?,
    )?;
    Ok(d)
}

/// The analysis as the command's JSON, as a dict; with `"per_event"` when asked.
fn analysis_dict<'py>(
    py: Python<'py>,
    a: &Analysis,
    per_event: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let d = from_json(py, &to_json(a)?)?;
    if per_event {
        d.set_item("per_event", per_event_arrays(py, &a.per_event)?)?;
    }
    Ok(d)
}

/// An exception of type `T` with the attributes of [`GuvsortError`].
fn error<T: PyTypeInfo>(
    py: Python<'_>,
    msg: String,
    path: &Path,
    field: Option<&str>,
    exit_code: i32,
) -> PyResult<PyErr> {
    let e = PyErr::new::<T, _>(msg);
    let v = e.value(py);
    v.setattr("file", path.to_string_lossy().into_owned())?;
    v.setattr("field", field)?;
    v.setattr("exit_code", exit_code)?;
    Ok(e)
}

/// The dataset, attribute or column an [`IoError`] names.
fn io_field(e: &IoError) -> Option<String> {
    match e {
        IoError::Dataset { dataset, .. } => Some(dataset.clone()),
        IoError::Attribute { attribute, .. } => Some(attribute.clone()),
        IoError::Table {
            column: Some(c), ..
        }
        | IoError::MissingColumn { column: c, .. } => Some(c.clone()),
        IoError::NoContours { .. } => Some("events/contour".into()),
        _ => None,
    }
}

/// The Python exception of a failed [`analyze_file`].
fn file_error(py: Python<'_>, path: &Path, e: FileError, per_event: bool) -> PyResult<PyErr> {
    let cmd = analyze_command();
    let msg = e.to_string();
    match e {
        FileError::Io(e) => {
            let field = io_field(&e);
            error::<ReadError>(py, msg, path, field.as_deref(), 3)
        }
        FileError::Meta { source, .. } => {
            let (attribute, flag) = match &source {
                MetaError::Missing {
                    attribute, flag, ..
                }
                | MetaError::Invalid {
                    attribute, flag, ..
                } => (Some(*attribute), Some(*flag)),
                _ => (None, None),
            };
            let msg = format!(
                "{}: {}",
                path.display(),
                pythonize(&cmd, &source.to_string())
            );
            let err = error::<MetadataError>(py, msg, path, attribute, 3)?;
            // "--medium (or --viscosity)" → "medium".
            let option = flag.and_then(|f| {
                f.split_whitespace()
                    .next()
                    .map(|t| keyword(t.trim_start_matches('-')))
            });
            err.value(py).setattr("option", option)?;
            Ok(err)
        }
        FileError::Analysis {
            source: AnalysisError::NoEvents { partial, .. },
            ..
        } => {
            let err = error::<NoEventsError>(py, msg, path, None, 4)?;
            err.value(py)
                .setattr("analysis", analysis_dict(py, &partial, per_event)?)?;
            Ok(err)
        }
        // The mixture fit failed (the command's exit code 1), or a kind of error
        // this version does not know (FileError is non_exhaustive).
        _ => error::<GuvsortError>(py, msg, path, None, 1),
    }
}

/// Analyse one measurement with the batch method of `guvsort analyze`.
///
/// `path`: an .rtdc file (contours, masks, or only stored features) or a dclab TSV/CSV
/// export. The options are `guvsort analyze`'s flags with underscores, with the same
/// defaults (the list is `guvsort.ANALYZE_OPTIONS`): `components` (1–8 or "auto"),
/// `seed`, `mixture` ("deconvolved" or "plain"), the metadata `pixel_size`,
/// `flow_rate`, `channel_width`, `medium`, `temperature`, `viscosity` (None: the
/// file's value), the filters `max_area_ratio`, `area_min`, `area_max`, `max_deform`,
/// `d_floor`, and `no_pixelation_correction` (bool).
///
/// Returns the dict of `guvsort analyze FILE --json`. With `per_event=True` it also
/// has "per_event": a dict of numpy arrays, one per event (pandas.DataFrame takes it):
/// index, area_um, deform, deform_corrected, area_ratio, area_msd, pos_x, size_x,
/// ln_k, k_direct, posterior (float64, NaN where an event has no value), class (int64,
/// index into "populations", -1 none), flags (int64 bits: 1 outside the law's range,
/// 2 stiff-censored), reject and contour_error (str, "" none).
///
/// Raises ReadError, MetadataError or NoEventsError (a GuvsortError each, naming the
/// file); TypeError for an unknown keyword, ValueError for a bad value.
#[pyfunction]
#[pyo3(signature = (path, *, per_event = false, **options))]
fn analyze<'py>(
    py: Python<'py>,
    path: PathBuf,
    per_event: bool,
    options: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyAny>> {
    let args = parse_options(&path, options)?;
    let cfg = guvsort::options::config(&args).map_err(|e| {
        PyValueError::new_err(format!(
            "analyze(): {}",
            pythonize(&analyze_command(), &e.to_string())
        ))
    })?;
    if path.is_dir() {
        // The command takes a directory as a series; this function takes one file.
        return Err(error::<ReadError>(
            py,
            format!(
                "{}: is a directory: analyze() takes one measurement file; call it for each \
                 file (`guvsort analyze DIR` analyses a directory's files as a series)",
                path.display()
            ),
            &path,
            None,
            3,
        )?);
    }
    let overrides = args.meta.overrides();
    // The GIL is released while the file is read and analysed.
    let out = py.detach(|| analyze_file(&path, &overrides, &cfg, &mut |_, _| {}));
    match out {
        Ok(fa) => analysis_dict(py, &fa.analysis, per_event),
        Err(e) => Err(file_error(py, &path, e, per_event)?),
    }
}

/// Shape-In features of one contour, as guvsort computes them for every event.
///
/// `contour`: an (N, 2) array (or nested sequence) of pixel coordinates (x, y), whole
/// numbers, as the .rtdc file's `events/contour/<i>`; `pixel_size`: µm per pixel.
/// Returns a dict: area_msd, area_cvx (px²), area_um (µm², the hull's), perimeter_cvx
/// (px), deform, area_ratio, pos_x, pos_y, size_x, size_y (µm).
///
/// Raises ValueError for a contour that is not (N, 2) whole pixels or gives no shape
/// (fewer than 3 distinct points, collinear, zero area), or a bad pixel size.
#[pyfunction]
#[pyo3(signature = (contour, pixel_size))]
fn features<'py>(
    py: Python<'py>,
    contour: &Bound<'py, PyAny>,
    pixel_size: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyAny>> {
    // Named here: pyo3's own message for a float argument does not name it.
    let pixel_size: f64 = match pixel_size.extract() {
        // (A bool would pass as 0 or 1 µm.)
        Ok(v) if !pixel_size.is_instance_of::<pyo3::types::PyBool>() => v,
        _ => {
            return Err(PyTypeError::new_err(format!(
                "features(): pixel_size must be a number (µm per pixel); got {}",
                pixel_size.get_type().name()?
            )))
        }
    };
    let np = py.import("numpy")?;
    let arr = np.call_method1("asarray", (contour,))?;
    let shape: Vec<usize> = arr.getattr("shape")?.extract()?;
    if shape.len() != 2 || shape[1] != 2 {
        return Err(PyValueError::new_err(format!(
            "features(): contour must be an (N, 2) array of pixel coordinates (x, y); its shape is {shape:?}"
        )));
    }
    let kind: String = arr.getattr("dtype")?.getattr("kind")?.extract()?;
    let whole = match kind.as_str() {
        "i" | "u" => true,
        "f" => {
            let round = np.call_method1("round", (&arr,))?;
            let same = np.call_method1("array_equal", (&arr, round))?;
            same.is_truthy()?
        }
        _ => false,
    };
    if !whole {
        return Err(PyValueError::new_err(format!(
            "features(): contour coordinates must be whole pixels (integers); got dtype {}",
            arr.getattr("dtype")?.str()?
        )));
    }
    let flat: Vec<f64> = arr
        .call_method1("astype", (np.getattr("float64")?,))?
        .call_method0("ravel")?
        .call_method0("tolist")?
        .extract()?;
    let coord = |v: f64| -> PyResult<i32> {
        if v >= f64::from(i32::MIN) && v <= f64::from(i32::MAX) {
            Ok(v as i32)
        } else {
            Err(PyValueError::new_err(format!(
                "features(): contour coordinate {v} is outside the 32-bit pixel range"
            )))
        }
    };
    let points = flat
        .chunks_exact(2)
        .map(|p| Ok(Point::new(coord(p[0])?, coord(p[1])?)))
        .collect::<PyResult<Vec<Point>>>()?;
    let f = FeatureExtractor::new()
        .compute(&points, pixel_size)
        .map_err(|e| PyValueError::new_err(format!("features(): {e}")))?;
    from_json(py, &to_json(&f)?)
}

/// guvsort's batch analysis of RT-DC measurements of giant unilamellar vesicles, as
/// `guvsort analyze` does it: deformation and area from each contour, the pixelation
/// correction, the direct law's K, a Gaussian mixture on ln K, and the collective K
/// of each class.
///
/// - `analyze(path, *, per_event=False, **options) -> dict`: the JSON of
///   `guvsort analyze FILE --json`; the options are the command's flags with
///   underscores (`guvsort.ANALYZE_OPTIONS`), e.g. `components=3, temperature=24`.
/// - `features(contour, pixel_size) -> dict`: the Shape-In features of one contour.
///
/// Errors are `GuvsortError` and its subclasses `ReadError`, `MetadataError` and
/// `NoEventsError`; see each one's help.
#[pymodule]
#[pyo3(name = "guvsort")]
fn guvsort_module(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add_function(wrap_pyfunction!(analyze, m)?)?;
    m.add_function(wrap_pyfunction!(features, m)?)?;
    m.add("GuvsortError", py.get_type::<GuvsortError>())?;
    m.add("ReadError", py.get_type::<ReadError>())?;
    m.add("MetadataError", py.get_type::<MetadataError>())?;
    m.add("NoEventsError", py.get_type::<NoEventsError>())?;
    let names: Vec<String> = option_longs(&analyze_command())
        .iter()
        .map(|l| keyword(l))
        .collect();
    m.add("ANALYZE_OPTIONS", PyTuple::new(py, names)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
