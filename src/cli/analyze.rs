//! `guvsort analyze`: the paper's batch method on one file, or on a series of files
//! ([`super::series`]: several files, a directory or a pattern).

use super::{exit, CliError, CliResult, MetaArgs, Progress};
use crate::analysis::{self, Analysis, AnalysisConfig, AnalysisError};
use crate::features::FeatureExtractor;
use crate::geometry::Point;
use crate::io::load::{is_table, FileAnalysis, FileError};
use crate::io::rtdc::RtdcFile;
use crate::measurement::Measurement;
use crate::mixture::Components;
use clap::Args;
use std::io::Write;
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, Args)]
#[command(after_help = "\
Examples:
  guvsort analyze m.rtdc                         table of classes and K
  guvsort analyze m.rtdc --components 3 --json   the paper's 3-class fit, as JSON
  guvsort analyze m.tsv --pixel-size 0.34 --flow-rate 0.04 --channel-width 20 \\
      --medium CellCarrierB --temperature 23.7   a dclab TSV export (area_um, deform)
  guvsort analyze day1/ --summary day1.tsv --plot day1.svg
                                                 a series: every .rtdc/.tsv/.csv of a
                                                 directory, in parallel, one row per
                                                 file and population
  guvsort analyze 'day1/dopc_*.rtdc' b.rtdc --json --jobs 2

With more than one input (or a directory or a pattern) every file gets the same
options and is analysed on its own; a file that fails is listed with its error and
exit code and does not stop the others; the exit code is 0 when every file was
analysed, else that of the first failing file in input order.

The JSON schema is documented in the README (`analyze --json`).")]
pub struct AnalyzeArgs {
    /// Measurements: .rtdc files (HDF5, Shape-In/dclab) or TSV/CSV exports with at
    /// least `area_um` and `deform` columns; a directory stands for its .rtdc, .tsv
    /// and .csv files (not recursive), a file name with `*` or `?` for the files it
    /// matches in its directory.
    #[arg(required = true, num_args = 1.., value_name = "FILE")]
    pub files: Vec<PathBuf>,
    /// Series: one row per file and population, tab-separated, to this file (columns
    /// as in `--json`'s `rows`).
    #[arg(long, value_name = "OUT.tsv")]
    pub summary: Option<PathBuf>,
    /// Series: files analysed at once (default: the machine's cores; ignored for one
    /// file).
    #[arg(long, value_name = "N")]
    pub jobs: Option<usize>,
    /// Mixture components on ln K: 2 (vesicles + outliers), 3 (two vesicle kinds +
    /// outliers), any count up to 8, or `auto` (lowest BIC over 1–4).
    #[arg(long, default_value = "2", value_parser = parse_components)]
    pub components: Components,
    /// Print one JSON object on stdout instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Write one row per event (tab-separated) to this file; also when no event
    /// passes the filters (exit 4). One input only.
    #[arg(long, value_name = "OUT.tsv")]
    pub events: Option<PathBuf>,
    /// Write an SVG figure: ln K histogram with components, D vs A with fit lines;
    /// for a series, K (collective, with its CI) per file and population.
    #[arg(long, value_name = "OUT.svg")]
    pub plot: Option<PathBuf>,
    /// Write the analysed events (contours, Shape-In features) with their per-event
    /// results as dclab user-defined features (`userdef0..9`, see
    /// `guvsort::cli::analyze::EXPORT_USERDEF`) and the analysis JSON as the log
    /// `guvsort-analysis`, to this .rtdc file; also when no event passes the
    /// filters. Needs one .rtdc input.
    #[arg(long, value_name = "OUT.rtdc")]
    pub export: Option<PathBuf>,
    #[command(flatten)]
    pub meta: MetaArgs,
    #[command(flatten)]
    pub filters: FilterArgs,
    /// Seed of the mixture initialisation (results are deterministic given the seed).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Population model: `deconvolved` (components of the vesicles' true ln K, each
    /// event's measurement error of D deconvolved; `lnk_sd` is the population's spread)
    /// or `plain` (the paper's Gaussian mixture on the measured ln K).
    #[arg(long, default_value = "deconvolved", value_name = "MODEL")]
    pub mixture: crate::mixture::MixtureKind,
}

/// Event filters and law settings shared by `analyze` and the live service's config.
#[derive(Debug, Clone, Args)]
pub struct FilterArgs {
    /// Drop events with porosity (area_ratio) above this.
    #[arg(long, default_value_t = 1.03, value_name = "RATIO")]
    pub max_area_ratio: f64,
    /// Smallest area kept, µm².
    #[arg(long, default_value_t = 60.0, value_name = "UM2")]
    pub area_min: f64,
    /// Largest area kept, µm².
    #[arg(long, default_value_t = 225.0, value_name = "UM2")]
    pub area_max: f64,
    /// Largest corrected D kept.
    #[arg(long, default_value_t = 0.1, value_name = "D")]
    pub max_deform: f64,
    /// Resolution floor of the corrected D: below it an event is censored (K is a
    /// lower bound, flag stiff_censored).
    #[arg(long, default_value_t = crate::physics::DirectLaw::DEFAULT_D_FLOOR, value_name = "D")]
    pub d_floor: f64,
    /// Do not apply the pixelation correction (input already corrected).
    #[arg(long)]
    pub no_pixelation_correction: bool,
}

impl FilterArgs {
    pub fn config(&self, components: Components, seed: u64) -> Result<AnalysisConfig, CliError> {
        let bad =
            |what: &str, v: f64| CliError::bad_input(anyhow::anyhow!("{what} = {v} is not valid"));
        if !(self.max_area_ratio.is_finite() && self.max_area_ratio >= 1.0) {
            return Err(bad("--max-area-ratio (must be ≥ 1)", self.max_area_ratio));
        }
        if !(self.area_min.is_finite()
            && self.area_max.is_finite()
            && self.area_min < self.area_max)
        {
            return Err(bad("--area-min/--area-max (need min < max)", self.area_min));
        }
        if !self.max_deform.is_finite() {
            return Err(bad("--max-deform", self.max_deform));
        }
        if !(self.d_floor.is_finite() && self.d_floor > 0.0) {
            return Err(bad("--d-floor (must be > 0)", self.d_floor));
        }
        let mut cfg = AnalysisConfig {
            components,
            seed,
            pixelation_correction: !self.no_pixelation_correction,
            ..AnalysisConfig::default()
        };
        cfg.filters.max_area_ratio = self.max_area_ratio;
        cfg.filters.area_um = (self.area_min, self.area_max);
        cfg.filters.max_deform = self.max_deform;
        cfg.direct_law.d_floor = self.d_floor;
        Ok(cfg)
    }
}

fn parse_components(s: &str) -> Result<Components, String> {
    if s.eq_ignore_ascii_case("auto") {
        return Ok(Components::Auto { max: 4 });
    }
    match s.parse::<usize>() {
        Ok(k) if (1..=8).contains(&k) => Ok(Components::Fixed(k)),
        _ => Err(format!(
            "{s:?} is not a component count: give 1–8 or `auto`"
        )),
    }
}

/// A `(done, total)` callback that shows "reading events" on stderr when `show` (and
/// stderr is a terminal and the file is long: [`Progress`]).
fn progress_bar(show: bool) -> impl FnMut(usize, usize) {
    let mut bar: Option<Progress> = None;
    move |done, total| {
        bar.get_or_insert_with(|| Progress::new("reading events", if show { total } else { 0 }))
            .tick(done);
    }
}

/// The analysis settings of `args` (filters, components, seed, model).
///
/// # Errors
/// An invalid filter value, exit code 3.
pub fn config(args: &AnalyzeArgs) -> Result<AnalysisConfig, CliError> {
    let mut cfg = args.filters.config(args.components, args.seed)?;
    cfg.mixture = args.mixture;
    Ok(cfg)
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
            };
            FileOutcome {
                analysis,
                measurement,
                error: Some(error),
            }
        }
    }
}

pub fn run(args: &AnalyzeArgs) -> CliResult {
    let cfg = config(args)?;
    let inputs = super::series::expand_inputs(&args.files)?;
    // A --summary makes a series of one file too (a pattern may match one file).
    if inputs.series || args.summary.is_some() {
        return super::series::run(args, &cfg, &inputs.files);
    }
    let file = &inputs.files[0];
    if args.export.is_some() && is_table(file) {
        return Err(CliError::bad_input(anyhow::anyhow!(
            "--export needs an .rtdc input (with contours or masks); {} is a table",
            file.display()
        )));
    }
    let out = analyze_file(file, args, &cfg, true);
    // --events and --export are written whenever the events were read, also when none
    // passed the filters.
    if let Some(a) = &out.analysis {
        if let Some(p) = &args.events {
            write_events(p, a).map_err(|e| anyhow::anyhow!("writing {}: {e}", p.display()))?;
        }
        if let (Some(p), Some(meas)) = (&args.export, &out.measurement) {
            export(file, p, a, meas, args.meta.overrides().pixel_size_um)
                .map_err(|e| anyhow::anyhow!("writing {}: {e:#}", p.display()))?;
        }
    }
    if let Some(e) = out.error {
        return Err(e);
    }
    let a = out.analysis.expect("an analysis when there is no error");
    if let Some(p) = &args.plot {
        let title = format!(
            "{} — {} events used",
            file.file_name().map_or_else(
                || file.display().to_string(),
                |n| n.to_string_lossy().into_owned()
            ),
            a.events.used
        );
        std::fs::write(p, crate::plot::render(&a, &title))
            .map_err(|e| anyhow::anyhow!("writing {}: {e}", p.display()))?;
    }
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    if args.json {
        serde_json::to_writer_pretty(&mut out, &a)?;
        writeln!(out)?;
    } else {
        print_table(&mut out, file, &a)?;
    }
    Ok(())
}

/// Meaning of `userdef0..9` in an `analyze --export` file. `userdef0..8` are laid out
/// as the live recorder's ([`crate::record::USERDEF`], same indices
/// [`crate::record::userdef`]) so one reader serves both; what a batch analysis has no
/// value for gets a "not applicable" code:
///
/// | feature | content |
/// |---|---|
/// | `userdef0` | ln K, direct law (N/m); NaN when none (rejected, degenerate) — a lower bound when censored (see `userdef9`) |
/// | `userdef1` | K = exp(`userdef0`), N/m |
/// | `userdef2` | class (index into the JSON's `populations`, sorted by mean ln K); −1 none |
/// | `userdef3` | posterior probability of that class; NaN none |
/// | `userdef4` | verdict: 2 reject (the event failed a filter), 255 = not applicable (nothing is sorted in a batch analysis) |
/// | `userdef5` | reason: the `guvsort_proto::ReasonCode` of the filter that rejected it (REJECT_CONTOUR, REJECT_POROSITY, REJECT_AREA, REJECT_DEFORM), 65535 = not applicable (accepted) |
/// | `userdef6` | D after pixelation correction; NaN when absent |
/// | `userdef7` | event index (0-based, row of the input) |
/// | `userdef8` | decision latency: always NaN (no live decision) |
/// | `userdef9` | law flags (bits): 1 outside the law's range, 2 stiff-censored (K is a lower bound) |
pub const EXPORT_USERDEF: [&str; 10] = [
    crate::record::USERDEF[0],
    crate::record::USERDEF[1],
    "class (index into the analysis JSON's populations); -1 = none",
    crate::record::USERDEF[3],
    "verdict code: 2 reject (filtered out), 255 = not applicable (batch analysis sorts nothing)",
    "reason code (guvsort_proto::ReasonCode) of the rejecting filter; 65535 = not applicable (accepted)",
    crate::record::USERDEF[6],
    "event index (0-based, row of the input file)",
    "decision latency: NaN (not applicable to a batch analysis)",
    "law flags (bits): 1 outside the law's range, 2 stiff-censored (K is a lower bound)",
];

/// `userdef4` of an accepted event in an export: no verdict applies.
pub const VERDICT_NOT_APPLICABLE: f64 = 255.0;
/// `userdef5` of an accepted event in an export: no reason applies.
pub const REASON_NOT_APPLICABLE: f64 = 65535.0;

/// The `userdef0..9` values of one analysed event ([`EXPORT_USERDEF`]).
pub fn export_extras(r: &analysis::EventResult) -> [f64; 10] {
    use guvsort_proto::ReasonCode;
    let nan = f64::NAN;
    let ln_k = r.ln_k.unwrap_or(nan);
    let (verdict, reason) = match r.reject {
        None => (VERDICT_NOT_APPLICABLE, REASON_NOT_APPLICABLE),
        Some(x) => {
            let code = match x {
                analysis::RejectReason::Porosity => ReasonCode::REJECT_POROSITY,
                analysis::RejectReason::Area => ReasonCode::REJECT_AREA,
                analysis::RejectReason::Deform => ReasonCode::REJECT_DEFORM,
                analysis::RejectReason::Contour | analysis::RejectReason::NotFinite => {
                    ReasonCode::REJECT_CONTOUR
                }
            };
            (
                f64::from(guvsort_proto::Verdict::Reject.code()),
                f64::from(code.code()),
            )
        }
    };
    [
        ln_k,
        ln_k.exp(),
        r.class.map_or(-1.0, |c| c as f64),
        r.posterior.unwrap_or(nan),
        verdict,
        reason,
        r.deform_corrected.unwrap_or(nan),
        r.index as f64,
        nan,
        f64::from(r.flags.0),
    ]
}

/// Writes `--export`: every event of `input` (contour, Shape-In features computed at
/// the analysis' pixel size) with [`export_extras`], the input's metadata, and the
/// analysis JSON as `logs/guvsort-analysis`.
fn export(
    input: &Path,
    out: &Path,
    a: &Analysis,
    meas: &Measurement,
    pixel_size_um: Option<f64>,
) -> anyhow::Result<()> {
    use crate::io::rtdc_write::{EventFeatures, Log, RtdcWriter, WriteMeta};
    let mut f = RtdcFile::open(input)?;
    let src_meta = f.meta().clone();
    let mut meta = crate::record::meta_from_attrs(input, f.attrs()).unwrap_or_else(|_| {
        let sample = src_meta.sample.clone().unwrap_or_else(|| {
            input
                .file_stem()
                .map_or_else(|| "guvsort".into(), |s| s.to_string_lossy().into_owned())
        });
        WriteMeta::channel(
            &sample,
            meas.pixel_size_um,
            meas.channel_width_um,
            meas.flow_rate_ul_s,
            src_meta.medium.as_deref().unwrap_or("other"),
            meas.temperature_c.unwrap_or(f64::NAN),
        )
    });
    // What the analysis used wins over what the file says.
    meta.pixel_size_um = meas.pixel_size_um;
    meta.channel_width_um = meas.channel_width_um;
    meta.masks = false;
    meta.userdef = EXPORT_USERDEF.iter().map(|s| s.to_string()).collect();
    meta.user
        .retain(|(k, _)| !k.starts_with("guvsort analysis"));
    meta.user.push((
        "guvsort analysis source".into(),
        input.display().to_string(),
    ));
    meta.user.push((
        "guvsort analysis viscosity mPa s".into(),
        meas.viscosity_mpa_s.to_string(),
    ));
    let json = serde_json::to_string_pretty(a)?;
    meta.logs = vec![Log {
        name: "guvsort-analysis".into(),
        lines: json.lines().map(str::to_string).collect(),
    }];
    meta.software_version = format!("guvsort {} (analyze --export)", env!("CARGO_PKG_VERSION"));
    let px = pixel_size_um.unwrap_or(meas.pixel_size_um);
    let mut w = RtdcWriter::create(out, &meta)?;
    let frames = f.feature("frame")?;
    let times = f.feature("time")?;
    let mut fx = FeatureExtractor::new();
    let mut contour: Vec<Point> = Vec::new();
    let nan = f64::NAN;
    let no_shape = crate::features::Features {
        area_msd: nan,
        area_cvx: nan,
        area_um: nan,
        perimeter_cvx: nan,
        deform: nan,
        area_ratio: nan,
        pos_x: nan,
        pos_y: nan,
        size_x: nan,
        size_y: nan,
    };
    for r in &a.per_event {
        let i = r.index;
        f.contour(i, &mut contour)?;
        let shape = fx.compute(&contour, px).unwrap_or(no_shape);
        let frame = frames
            .as_ref()
            .and_then(|v| v.get(i))
            .copied()
            .filter(|x| x.is_finite() && *x >= 0.0)
            .map_or(i as u64, |x| x as u64);
        let time_s = times
            .as_ref()
            .and_then(|v| v.get(i))
            .copied()
            .unwrap_or(nan);
        w.push_event(
            &contour,
            &EventFeatures {
                shape,
                frame,
                time_s,
            },
            &export_extras(r),
        )?;
    }
    w.finish()?;
    Ok(())
}

fn opt(v: Option<f64>) -> String {
    v.filter(|x| x.is_finite())
        .map_or(String::new(), |x| format!("{x}"))
}

/// Writes the per-event table: header first, tab-separated, empty where a value does
/// not exist (never NaN).
pub fn write_events(path: &Path, a: &Analysis) -> std::io::Result<()> {
    let mut w = std::io::BufWriter::new(std::fs::File::create(path)?);
    writeln!(w, "index\tarea_um\tdeform\tdeform_corrected\tarea_ratio\tarea_msd\tpos_x\tsize_x\tk_direct\tclass\tposterior\tflags\treject")?;
    for r in &a.per_event {
        let m = r.measured;
        writeln!(
            w,
            "{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}",
            r.index,
            opt(m.map(|m| m.area_um)),
            opt(m.map(|m| m.deform)),
            opt(r.deform_corrected),
            opt(m.and_then(|m| m.area_ratio)),
            opt(m.and_then(|m| m.area_msd)),
            opt(m.and_then(|m| m.pos_x)),
            opt(m.and_then(|m| m.size_x)),
            opt(r.ln_k.map(f64::exp)),
            r.class.map_or(String::new(), |c| c.to_string()),
            opt(r.posterior),
            r.flags.to_list(),
            r.reject.map_or("-", |x| x.name()),
        )?;
    }
    w.flush()
}

fn print_table(out: &mut impl Write, file: &Path, a: &Analysis) -> std::io::Result<()> {
    let m = &a.measurement;
    writeln!(out, "{}", file.display())?;
    writeln!(
        out,
        "  pixel {} µm, flow {} µL/s, channel {} µm, viscosity {:.3} mPa·s{}",
        m.pixel_size_um,
        m.flow_rate_ul_s,
        m.channel_width_um,
        m.viscosity_mpa_s,
        m.temperature_c
            .map_or(String::new(), |t| format!(", {t} °C"))
    )?;
    let rej: Vec<String> = a
        .events
        .rejected
        .iter()
        .map(|(k, v)| format!("{k} {v}"))
        .collect();
    writeln!(
        out,
        "  events: {} read, {} used ({} censored stiff, {} outside the law's range), rejected: {}",
        a.events.total,
        a.events.used,
        a.events.censored,
        a.events.outside_law_range,
        if rej.is_empty() {
            "none".to_string()
        } else {
            rej.join(", ")
        }
    )?;
    writeln!(out)?;
    writeln!(out, "  class role     weight     n  ln K mean  ln K sd  K direct median  K direct mean  K collective [95 % CI]        N/m")?;
    for (i, p) in a.populations.iter().enumerate() {
        let f3 = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{x:.3}"));
        let end = |v: Option<f64>, none: &str| v.map_or(none.to_string(), |x| format!("{x:.3}"));
        let ci = p.k_collective_ci.map_or(String::new(), |[lo, hi]| {
            format!("[{}, {}]", end(lo, "0"), end(hi, "unbounded"))
        });
        writeln!(
            out,
            "  {i:>5} {:<8} {:>6.3} {:>5} {:>10.3} {:>8.3} {:>16} {:>14} {:>13} {:<18} {}",
            format!("{:?}", p.role).to_lowercase(),
            p.weight,
            p.n,
            p.lnk_mean,
            p.lnk_sd,
            f3(p.k_direct_median),
            f3(p.k_direct_mean),
            f3(p.k_collective),
            ci,
            p.flags.join(",")
        )?;
    }
    for w in &a.warnings {
        writeln!(out, "  warning: {w}")?;
    }
    Ok(())
}
