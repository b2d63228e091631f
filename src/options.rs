//! The options of `guvsort analyze` as a library: their clap definition (flags, help,
//! defaults, value parsers) and what they mean as an [`AnalysisConfig`], shared by the
//! binary and the Python package (`guvsort.analyze(path, **options)` parses its
//! keywords with this definition), so the two cannot drift apart.

use crate::analysis::AnalysisConfig;
use crate::mixture::Components;
use clap::Args;
use std::path::PathBuf;

/// `cmd` with every option that takes a value taking a negative number too
/// (`--temperature -5`, `--delay-us -5`), in `cmd` and all its subcommands. Without it
/// clap reads `-5` as an unknown flag ("tip: use '-- -5'"), and the check that names
/// the option and the value never runs. The binary parses its whole command line with
/// it; a program that builds a [`clap::Command`] from [`AnalyzeArgs`] can do the same
/// (`--flag=-5` needs nothing).
pub fn with_negative_values(cmd: clap::Command) -> clap::Command {
    cmd.mut_args(|a| {
        if a.get_action().takes_values() {
            a.allow_negative_numbers(true)
        } else {
            a
        }
    })
    .mut_subcommands(with_negative_values)
}

/// An option's value is out of its range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{option} = {value} is not valid ({rule})")]
pub struct OptionError {
    /// The option (flag), e.g. `--d-floor`.
    pub option: &'static str,
    /// Its rule, e.g. `must be > 0`.
    pub rule: String,
    /// The value given.
    pub value: f64,
}

/// Measurement metadata given on the command line; each wins over the file's value.
#[derive(Debug, Clone, Default, Args)]
pub struct MetaArgs {
    /// Pixel size in µm/pixel [file: imaging:pixel size].
    #[arg(long, value_name = "UM")]
    pub pixel_size: Option<f64>,
    /// Total flow rate (sample + sheath) in µL/s [file: setup:flow rate].
    #[arg(long, value_name = "UL_S")]
    pub flow_rate: Option<f64>,
    /// Channel width in µm [file: setup:channel width].
    #[arg(long, value_name = "UM")]
    pub channel_width: Option<f64>,
    /// Medium: CellCarrier (0.49 % MC-PBS), CellCarrierB (0.59 %), 0.83%, water
    /// [file: setup:medium]. Its viscosity is computed from temperature, flow rate and
    /// channel width (Büyükurgancı 2022; water: Kestin 1978).
    #[arg(long, value_name = "NAME")]
    pub medium: Option<String>,
    /// Temperature in °C [file: setup:temperature].
    #[arg(long, value_name = "C")]
    pub temperature: Option<f64>,
    /// Viscosity in mPa·s; skips the medium model.
    #[arg(long, value_name = "MPA_S")]
    pub viscosity: Option<f64>,
}

impl MetaArgs {
    pub fn overrides(&self) -> crate::measurement::Overrides {
        crate::measurement::Overrides {
            pixel_size_um: self.pixel_size,
            flow_rate_ul_s: self.flow_rate,
            channel_width_um: self.channel_width,
            medium: self.medium.clone(),
            temperature_c: self.temperature,
            viscosity_mpa_s: self.viscosity,
        }
    }
}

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
    /// Measurements: .rtdc files (HDF5, Shape-In/dclab; features computed from the
    /// contours or the masks, or, in a file with neither, its stored `area_um` and
    /// `deform` used as they are) or TSV/CSV exports with at least `area_um` and
    /// `deform` columns; a directory stands for its .rtdc, .tsv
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
    /// `guvsort_io::export::EXPORT_USERDEF`) and the analysis JSON as the log
    /// `guvsort-analysis`, to this .rtdc file; also when no event passes the
    /// filters. Needs one .rtdc input with contours or masks.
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
    /// The analysis settings of these filters with `components` and `seed`.
    ///
    /// # Errors
    /// A value out of its range (the option, its value and the rule).
    pub fn config(&self, components: Components, seed: u64) -> Result<AnalysisConfig, OptionError> {
        let bad = |option: &'static str, rule: &str, value: f64| OptionError {
            option,
            rule: rule.to_string(),
            value,
        };
        if !(self.max_area_ratio.is_finite() && self.max_area_ratio >= 1.0) {
            return Err(bad("--max-area-ratio", "must be ≥ 1", self.max_area_ratio));
        }
        for (option, v) in [("--area-min", self.area_min), ("--area-max", self.area_max)] {
            if !v.is_finite() {
                return Err(bad(option, "must be finite", v));
            }
        }
        if self.area_min >= self.area_max {
            return Err(bad(
                "--area-min",
                &format!("must be below --area-max = {}", self.area_max),
                self.area_min,
            ));
        }
        if !self.max_deform.is_finite() {
            return Err(bad("--max-deform", "must be finite", self.max_deform));
        }
        if !(self.d_floor.is_finite() && self.d_floor > 0.0) {
            return Err(bad("--d-floor", "must be > 0", self.d_floor));
        }
        if self.max_deform <= self.d_floor {
            return Err(bad(
                "--max-deform",
                "must be above --d-floor: every event kept would be censored",
                self.max_deform,
            ));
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

/// The analysis settings of `args` (filters, components, seed, model).
///
/// # Errors
/// An invalid filter value (the command exits 3).
pub fn config(args: &AnalyzeArgs) -> Result<AnalysisConfig, OptionError> {
    let mut cfg = args.filters.config(args.components, args.seed)?;
    cfg.mixture = args.mixture;
    // One file: its fit on every core (the result does not depend on the count; a
    // series divides the cores among the files it analyses at once).
    cfg.threads = cores();
    Ok(cfg)
}

/// The machine's cores (1 when unknown).
pub fn cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}
