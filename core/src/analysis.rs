//! The paper's batch method ("combined fitting", SCIENCE §6) over one measurement.
//!
//! ```text
//! events ─▶ features ─▶ filters (porosity, area, D) ─▶ pixelation correction
//!        ─▶ direct law: x = ln K per event (D below the floor: censored lower bound)
//!        ─▶ Gaussian mixture on x (uncensored events) ─▶ hard assignment
//!        ─▶ per class: collective law on (A, D_corrected) with a 95 % CI,
//!           direct-law median and mean of K
//! ```
//!
//! Censored events (corrected D below the resolution floor, a vesicle too stiff to
//! resolve) carry no finite ln K. They are kept out of the EM fit, given to the
//! stiffest class (highest mean ln K), counted, and — as ordinary measurements of D —
//! take part in that class's collective regression: dropping them would bias a stiff
//! population's K upward (SCIENCE §6). Their posterior is the censored-likelihood one,
//! P(k | x ≥ x_floor) ∝ w_k·(1 − Φ((x_floor − μ_k)/σ_k)).
//!
//! Roles: with two or more components the one with the lowest mean is the `outlier`
//! class (doublets and bad contours show a high D, hence a low K); the others are
//! `vesicle` classes. With one component it is a `vesicle` class.
//!
//! This module does no I/O: it takes per-event measured values and returns an
//! [`Analysis`], which serialises to the `analyze --json` schema (README).

use crate::features::{ContourError, Features};
use crate::measurement::Measurement;
use crate::mixture::model::{self as mixture_model, FitEvent, MixtureKind};
use crate::mixture::{self, Components, DeconvOptions, DeformObs, FitOptions, Gmm, MAX_COMPONENTS};
use crate::physics::laws::{CollectiveLaw, DirectLaw, LawFlags, A_HAT_RANGE};
use crate::physics::pixelation::pixelation_offset;
use crate::population::{self, CollectiveK};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// What is known of one event before any decision: its measured shape values.
/// Contours give all of them; a TSV export may give only `area_um` and `deform`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Measured {
    pub area_um: f64,
    /// Uncorrected D, as Shape-In stores it.
    pub deform: f64,
    pub area_ratio: Option<f64>,
    pub area_msd: Option<f64>,
    pub pos_x: Option<f64>,
    pub size_x: Option<f64>,
}

impl From<&Features> for Measured {
    fn from(f: &Features) -> Self {
        Measured {
            area_um: f.area_um,
            deform: f.deform,
            area_ratio: Some(f.area_ratio),
            area_msd: Some(f.area_msd),
            pos_x: Some(f.pos_x),
            size_x: Some(f.size_x),
        }
    }
}

/// Why an event was not used for the population. Names are stable (JSON keys).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RejectReason {
    /// The contour is degenerate (fewer than 3 distinct points, collinear, zero area).
    Contour,
    /// area_ratio above the porosity limit (doublets, jagged contours).
    Porosity,
    /// Area outside the configured range.
    Area,
    /// Corrected D above the configured maximum.
    Deform,
    /// A measured value is not a finite number (TSV input).
    NotFinite,
}

impl RejectReason {
    pub fn name(self) -> &'static str {
        match self {
            RejectReason::Contour => "contour",
            RejectReason::Porosity => "porosity",
            RejectReason::Area => "area",
            RejectReason::Deform => "deform",
            RejectReason::NotFinite => "not_finite",
        }
    }
}

/// The paper's event filters (SCIENCE §6, paper "Data analysis"); all configurable.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Filters {
    /// Maximum porosity (area_ratio). Paper: 1.03.
    pub max_area_ratio: f64,
    /// Area range, µm². Paper: [60, 225].
    pub area_um: (f64, f64),
    /// Maximum corrected D. Paper: 0.1.
    pub max_deform: f64,
}

impl Default for Filters {
    fn default() -> Self {
        Filters {
            max_area_ratio: 1.03,
            area_um: (60.0, 225.0),
            max_deform: 0.1,
        }
    }
}

impl Filters {
    /// The first filter an event fails, in the order porosity, area, deform.
    pub fn check(&self, m: &Measured, deform_corrected: f64) -> Option<RejectReason> {
        if !(m.area_um.is_finite()
            && m.deform.is_finite()
            && m.area_ratio.is_none_or(f64::is_finite))
        {
            return Some(RejectReason::NotFinite);
        }
        if m.area_ratio.is_some_and(|r| r > self.max_area_ratio) {
            return Some(RejectReason::Porosity);
        }
        if m.area_um < self.area_um.0 || m.area_um > self.area_um.1 {
            return Some(RejectReason::Area);
        }
        if deform_corrected > self.max_deform {
            return Some(RejectReason::Deform);
        }
        None
    }
}

/// Everything the batch method can be told.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AnalysisConfig {
    pub filters: Filters,
    /// Apply the pixelation correction (off when the input is already corrected).
    pub pixelation_correction: bool,
    pub direct_law: DirectLaw,
    pub collective_law: CollectiveLaw,
    pub components: Components,
    pub seed: u64,
    /// Confidence level of the collective K interval.
    pub confidence: f64,
    /// The population model: the mixture on the true ln K that deconvolves each
    /// event's measurement error (default), or the paper's plain mixture on the
    /// measured ln K ([`crate::mixture::model`]).
    pub mixture: MixtureKind,
    /// Scatter of a vesicle's own D (shape, focus) added to the pixel grid's in the
    /// per-event measurement error ([`crate::physics::resolution`]).
    pub shape_sd: f64,
    /// Threads of the deconvolved fit's E-step (default 1). The result does not depend
    /// on it ([`DeconvOptions::threads`]); not part of the JSON.
    #[serde(skip)]
    pub threads: usize,
}

impl Default for AnalysisConfig {
    fn default() -> Self {
        AnalysisConfig {
            filters: Filters::default(),
            pixelation_correction: true,
            direct_law: DirectLaw::default(),
            collective_law: CollectiveLaw::default(),
            components: Components::Fixed(2),
            seed: 0,
            confidence: 0.95,
            mixture: MixtureKind::Deconvolved,
            shape_sd: crate::physics::resolution::DEFAULT_SHAPE_SD,
            threads: 1,
        }
    }
}

/// One event's results (a row of `analyze --events`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EventResult {
    pub index: usize,
    /// `None` when the contour was degenerate.
    pub measured: Option<Measured>,
    pub deform_corrected: Option<f64>,
    /// ln K (N/m) by the direct law; a lower bound when censored.
    pub ln_k: Option<f64>,
    pub flags: LawFlags,
    pub reject: Option<RejectReason>,
    /// Class index into [`Analysis::populations`] (sorted by mean ln K).
    pub class: Option<usize>,
    pub posterior: Option<f64>,
    /// Why the contour was rejected, in words.
    pub contour_error: Option<String>,
}

/// Role of a mixture component.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    Outlier,
    Vesicle,
}

/// One class of the combined fit (an element of `populations` in the JSON).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Population {
    pub role: Role,
    /// Mixture weight.
    pub weight: f64,
    /// Events hard-assigned to the class (censored included).
    pub n: usize,
    /// Of those, censored (stiff) events.
    pub n_censored: usize,
    /// Mean and sd of the class's ln K (ln N/m) in the model: for the deconvolved
    /// model those of the vesicles' true ln K, for the plain one of the measured ln K.
    pub lnk_mean: f64,
    pub lnk_sd: f64,
    /// sd of the measured (direct-law) ln K of the class's uncensored events: the
    /// population's spread plus the camera's; `null` with fewer than two.
    pub lnk_sd_measured: Option<f64>,
    /// Median of the direct-law K of the class's events (censored at their bound), N/m;
    /// `null` beyond the range of a double.
    pub k_direct_median: Option<f64>,
    /// Mean of the direct-law K of the class's uncensored events, N/m; `null` without
    /// one, or beyond the range of a double.
    pub k_direct_mean: Option<f64>,
    /// K from the collective law on the class's events ("combined" K), N/m.
    pub k_collective: Option<f64>,
    /// Its confidence interval `[lo, hi]`; an end is `null` when unbounded (the slope's
    /// interval reaches 0), the whole is `null` without a fit.
    pub k_collective_ci: Option<[Option<f64>; 2]>,
    /// Slope (1/µm²) and intercept of D_corrected = s·A + c.
    pub slope: Option<f64>,
    pub slope_se: Option<f64>,
    pub intercept: Option<f64>,
    /// Notes such as "median is a lower bound (most events censored)".
    pub flags: Vec<String>,
}

/// Counts of what happened to the events.
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct EventCounts {
    pub total: usize,
    pub used: usize,
    pub rejected: BTreeMap<&'static str, usize>,
    pub censored: usize,
    pub outside_law_range: usize,
}

/// The mixture fit behind the classes.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MixtureSummary {
    /// `deconvolved` or `plain`.
    pub model: &'static str,
    pub components: usize,
    pub log_likelihood: f64,
    pub bic: f64,
    pub converged: bool,
    pub n_fit: usize,
}

/// The result of the batch method on one measurement.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Analysis {
    pub measurement: MeasurementSummary,
    pub events: EventCounts,
    pub populations: Vec<Population>,
    pub mixture: Option<MixtureSummary>,
    pub warnings: Vec<String>,
    #[serde(skip)]
    pub per_event: Vec<EventResult>,
    #[serde(skip)]
    pub model: Option<Gmm>,
}

/// The measurement block of the JSON output.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MeasurementSummary {
    pub pixel_size_um: f64,
    pub flow_rate_ul_s: f64,
    pub channel_width_um: f64,
    pub viscosity_mpa_s: f64,
    pub temperature_c: Option<f64>,
}

impl From<&Measurement> for MeasurementSummary {
    fn from(m: &Measurement) -> Self {
        MeasurementSummary {
            pixel_size_um: m.pixel_size_um,
            flow_rate_ul_s: m.flow_rate_ul_s,
            channel_width_um: m.channel_width_um,
            viscosity_mpa_s: m.viscosity_mpa_s,
            temperature_c: m.temperature_c,
        }
    }
}

/// [`AnalysisError::NoEvents`]'s message: a file without events says so; otherwise
/// how many were read and why they were rejected.
fn no_events_message(total: usize, rejected: &str) -> String {
    if total == 0 {
        "no event passed the filters: the input has no events".into()
    } else {
        format!(
            "no event passed the filters ({total} read; rejected: {rejected}) — loosen the filters or check the metadata"
        )
    }
}

/// Why the batch method could not run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum AnalysisError {
    /// `partial` is the analysis without a mixture: every event's measured values and
    /// why it was rejected, no populations — what `analyze --events` and `--export`
    /// still write, since a user needs the features most when nothing passes.
    #[error("{}", no_events_message(*total, rejected))]
    NoEvents {
        total: usize,
        rejected: String,
        partial: Box<Analysis>,
    },
    #[error("mixture fit failed: {0}")]
    Mixture(#[from] mixture::MixtureError),
}

/// A warning when most used events lie outside the laws' stated range of Â = A/L²
/// ([`A_HAT_RANGE`]): K there is extrapolated, and for most of a measurement that is a
/// wrong channel width or pixel size (a unit slip: 0.02 for 20 µm) more often than a
/// scene. In a 20 µm channel the default area filter (60–225 µm²) leaves almost no
/// event outside (none in 2000 of each simulated scene); in a 40 µm channel most are.
fn area_range_warning(rows: &[EventResult], channel_width_um: f64) -> Option<String> {
    let (lo, hi) = A_HAT_RANGE;
    let l2 = channel_width_um * channel_width_um;
    let used = rows.iter().filter(|r| r.reject.is_none());
    let (n, outside) = used.fold((0usize, 0usize), |(n, o), r| {
        let a_hat = r.measured.map_or(f64::NAN, |m| m.area_um / l2);
        (n + 1, o + usize::from(!(lo..=hi).contains(&a_hat)))
    });
    // 48–224 µm² in 20 µm, 0.000048–0.000224 in 0.02 µm.
    let sig3 = |x: f64| significant(x, 3);
    (2 * outside > n).then(|| {
        format!(
            "{outside} of {n} used events ({:.0} %) have A/L² outside the laws' stated \
             {lo}–{hi} (A outside {}–{} µm² in a {channel_width_um} µm channel): their K is \
             extrapolated; check the channel width and the pixel size",
            100.0 * outside as f64 / n as f64,
            sig3(lo * l2),
            sig3(hi * l2),
        )
    })
}

/// `x` to `digits` significant digits without trailing zeros (`0.3400000035762787` to
/// six: `0.34`; `224.0` to three: `224`), for numbers in messages and tables.
pub fn significant(x: f64, digits: i32) -> String {
    if !x.is_finite() || x == 0.0 {
        return x.to_string();
    }
    let decimals = (digits - 1 - x.abs().log10().floor() as i32).max(0) as usize;
    let s = format!("{x:.decimals$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

/// Per-event stage shared by the batch method and the live service: correction, direct
/// law, filters. Returns (D_corrected, direct K, reject reason).
pub fn per_event(
    m: &Measured,
    meas: &Measurement,
    ln_scale: f64,
    cfg: &AnalysisConfig,
) -> (f64, crate::physics::DirectK, Option<RejectReason>) {
    let dc = if cfg.pixelation_correction {
        m.deform - pixelation_offset(m.area_um, meas.pixel_size_um)
    } else {
        m.deform
    };
    let k = cfg
        .direct_law
        .ln_k(dc, m.area_um, meas.channel_width_um, ln_scale);
    (dc, k, cfg.filters.check(m, dc))
}

fn median_sorted(v: &[f64]) -> Option<f64> {
    let n = v.len();
    match n {
        0 => None,
        _ if n % 2 == 1 => Some(v[n / 2]),
        _ => Some(0.5 * (v[n / 2 - 1] + v[n / 2])),
    }
}

/// Each contour's measured values ([`analyze`]'s input): the Shape-In features at
/// `pixel_size_um` µm/pixel, or why the contour gave none.
pub fn measure<'a>(
    contours: impl IntoIterator<Item = &'a [crate::geometry::Point]>,
    pixel_size_um: f64,
) -> Vec<Result<Measured, ContourError>> {
    let mut fx = crate::features::FeatureExtractor::new();
    contours
        .into_iter()
        .map(|c| fx.compute(c, pixel_size_um).map(|f| Measured::from(&f)))
        .collect()
}

/// A used event (one that passed the filters) as [`analyze`]'s mixture models see it:
/// its ln K, whether it is censored, and its measured D with that D's error (SCIENCE §3
/// scatter, [`crate::physics::resolution`]).
pub fn fit_event(e: &EventResult, meas: &Measurement, cfg: &AnalysisConfig) -> FitEvent {
    let (a, dc) = (
        e.measured.map_or(0.0, |m| m.area_um),
        e.deform_corrected.unwrap_or_default(),
    );
    let sd_d = crate::physics::resolution::deform_sd(a, meas.pixel_size_um, cfg.shape_sd);
    // Used events have a finite D and an area inside the filter range (> 0); the
    // fallback keeps a pathological filter range (area 0 allowed) finite.
    let obs = DeformObs::new(
        &cfg.direct_law,
        dc,
        a,
        meas.channel_width_um,
        meas.ln_scale(),
        sd_d,
    )
    .unwrap_or(DeformObs {
        d: dc,
        b: 1.0,
        c: 0.0,
        sd_d: 1.0,
    });
    FitEvent {
        ln_k: e.ln_k.unwrap_or_default(),
        censored: e.flags.contains(LawFlags::STIFF_CENSORED),
        obs,
    }
}

/// Runs the batch method on the events of one measurement. `events[i]` is event i's
/// measured values, or why its contour gave none.
///
/// # Errors
/// [`AnalysisError::NoEvents`] when no event passes the filters;
/// [`AnalysisError::Mixture`] when the mixture cannot be fitted.
pub fn analyze(
    events: &[Result<Measured, ContourError>],
    meas: &Measurement,
    cfg: &AnalysisConfig,
) -> Result<Analysis, AnalysisError> {
    let ln_scale = meas.ln_scale();
    let mut counts = EventCounts {
        total: events.len(),
        ..EventCounts::default()
    };
    let mut warnings = Vec::new();
    if let crate::measurement::ViscositySource::Model {
        medium,
        extrapolated: true,
    } = meas.viscosity_source
    {
        let (lo, hi) = medium.valid_temperature();
        let t = meas
            .temperature_c
            .map_or("unknown".into(), |t| t.to_string());
        warnings.push(format!(
            "viscosity of {medium} extrapolated: temperature {t} °C is outside the model's {lo}–{hi} °C"
        ));
    }
    let mut rows = Vec::with_capacity(events.len());
    for (index, ev) in events.iter().enumerate() {
        let r = match ev {
            Err(e) => EventResult {
                index,
                measured: None,
                deform_corrected: None,
                ln_k: None,
                flags: LawFlags::empty(),
                reject: Some(RejectReason::Contour),
                class: None,
                posterior: None,
                contour_error: Some(e.to_string()),
            },
            Ok(m) => {
                let (dc, k, reject) = per_event(m, meas, ln_scale, cfg);
                let finite = reject != Some(RejectReason::NotFinite);
                EventResult {
                    index,
                    measured: Some(*m),
                    deform_corrected: finite.then_some(dc),
                    ln_k: finite.then_some(k.ln_k),
                    flags: if finite { k.flags } else { LawFlags::empty() },
                    reject,
                    class: None,
                    posterior: None,
                    contour_error: None,
                }
            }
        };
        match r.reject {
            Some(reason) => *counts.rejected.entry(reason.name()).or_default() += 1,
            None => {
                counts.used += 1;
                if r.flags.contains(LawFlags::STIFF_CENSORED) {
                    counts.censored += 1;
                }
                if r.flags.contains(LawFlags::OUTSIDE_LAW_RANGE) {
                    counts.outside_law_range += 1;
                }
            }
        }
        rows.push(r);
    }
    if !events
        .iter()
        .any(|e| e.as_ref().is_ok_and(|m| m.area_ratio.is_some()))
        && !events.is_empty()
    {
        warnings.push("no area_ratio in the input: the porosity filter was not applied".into());
    }
    let used: Vec<usize> = rows
        .iter()
        .filter(|r| r.reject.is_none())
        .map(|r| r.index)
        .collect();
    if used.is_empty() {
        let rejected = counts
            .rejected
            .iter()
            .map(|(k, v)| format!("{k} {v}"))
            .collect::<Vec<_>>()
            .join(", ");
        return Err(AnalysisError::NoEvents {
            total: counts.total,
            rejected,
            partial: Box::new(Analysis {
                measurement: meas.into(),
                events: counts,
                populations: Vec::new(),
                mixture: None,
                warnings,
                per_event: rows,
                model: None,
            }),
        });
    }
    if let Some(w) = area_range_warning(&rows, meas.channel_width_um) {
        warnings.push(w);
    }
    let censored: Vec<bool> = rows
        .iter()
        .map(|r| r.flags.contains(LawFlags::STIFF_CENSORED))
        .collect();
    let is_censored = |i: usize| censored[i];
    let fit_events: Vec<FitEvent> = used
        .iter()
        .map(|&i| fit_event(&rows[i], meas, cfg))
        .collect();
    let n_uncensored = fit_events.iter().filter(|e| !e.censored).count();
    let can_fit = match cfg.mixture {
        MixtureKind::Plain => n_uncensored > 0,
        MixtureKind::Deconvolved => !fit_events.is_empty(),
    };
    if n_uncensored == 0 && !can_fit {
        warnings.push(
            "every used event is censored (too stiff to resolve): no mixture, one class".into(),
        );
    }
    let (model, mixture_summary) = if !can_fit {
        (None, None)
    } else {
        let fit = mixture_model::fit_events(
            cfg.mixture,
            &fit_events,
            &FitOptions {
                components: cfg.components,
                seed: cfg.seed,
                ..FitOptions::default()
            },
            &DeconvOptions {
                threads: cfg.threads.max(1),
                ..DeconvOptions::default()
            },
        )?;
        let s = MixtureSummary {
            model: cfg.mixture.name(),
            components: fit.model.n_components(),
            log_likelihood: fit.log_likelihood,
            bic: fit.bic,
            converged: fit.converged,
            n_fit: fit.n_fit,
        };
        if !fit.converged {
            warnings.push("mixture EM did not converge within max_iter".into());
        }
        if let Some(w) = few_events_warning(fit.n_fit, fit.model.n_components()) {
            warnings.push(w);
        }
        (Some(fit.model), Some(s))
    };
    let k = model.as_ref().map_or(1, Gmm::n_components);
    let mut post = [0.0; MAX_COMPONENTS];
    for (fe, &i) in fit_events.iter().zip(&used) {
        let (class, p) = match &model {
            None => (0, 1.0),
            Some(g) => {
                let c = mixture_model::classify(cfg.mixture, g, fe, &mut post);
                (c, post[c])
            }
        };
        rows[i].class = Some(class);
        rows[i].posterior = Some(p);
    }
    let mut populations = Vec::with_capacity(k);
    for c in 0..k {
        let members: Vec<usize> = used
            .iter()
            .copied()
            .filter(|&i| rows[i].class == Some(c))
            .collect();
        let n_censored = members.iter().filter(|&&i| is_censored(i)).count();
        let a: Vec<f64> = members
            .iter()
            .map(|&i| rows[i].measured.map_or(0.0, |m| m.area_um))
            .collect();
        let d: Vec<f64> = members
            .iter()
            .map(|&i| rows[i].deform_corrected.unwrap_or_default())
            .collect();
        let mut lnk: Vec<f64> = members
            .iter()
            .map(|&i| rows[i].ln_k.unwrap_or_default())
            .collect();
        lnk.sort_by(f64::total_cmp);
        // A K beyond f64 (ln K in the thousands: metadata far off, said in the
        // warnings) has no value rather than an infinite one.
        let k_direct_median = median_sorted(&lnk).map(f64::exp).filter(|k| k.is_finite());
        let unc: Vec<f64> = members
            .iter()
            .filter(|&&i| !is_censored(i))
            .map(|&i| rows[i].ln_k.unwrap_or_default())
            .collect();
        let k_direct_mean = (!unc.is_empty())
            .then(|| unc.iter().map(|x| x.exp()).sum::<f64>() / unc.len() as f64)
            .filter(|k| k.is_finite());
        let lnk_sd_measured = (unc.len() >= 2).then(|| {
            let m = unc.iter().sum::<f64>() / unc.len() as f64;
            (unc.iter().map(|x| (x - m).powi(2)).sum::<f64>() / unc.len() as f64).sqrt()
        });
        let mut flags = Vec::new();
        if n_censored * 2 >= members.len().max(1) && n_censored > 0 {
            flags.push("k_direct_median_is_lower_bound".to_string());
        }
        let fit = population::fit_line(&a, &d, None);
        let ck: Option<CollectiveK> = fit.as_ref().and_then(|f| {
            population::collective_k(
                f,
                &cfg.collective_law,
                meas.channel_width_um,
                ln_scale,
                cfg.confidence,
            )
            .ok()
        });
        if fit.is_none() {
            flags.push("too_few_events_for_collective_fit".to_string());
        } else if ck.as_ref().is_some_and(|c| c.k.is_none()) {
            flags.push("non_positive_slope".to_string());
        }
        let (weight, lnk_mean, lnk_sd) = match &model {
            Some(g) => (g.weights()[c], g.means()[c], g.sds()[c]),
            None => (1.0, lnk.iter().sum::<f64>() / lnk.len().max(1) as f64, 0.0),
        };
        populations.push(Population {
            role: if k >= 2 && c == 0 {
                Role::Outlier
            } else {
                Role::Vesicle
            },
            weight,
            n: members.len(),
            n_censored,
            lnk_mean,
            lnk_sd,
            lnk_sd_measured,
            k_direct_median,
            k_direct_mean,
            k_collective: ck.as_ref().and_then(|c| c.k),
            k_collective_ci: ck
                .as_ref()
                .filter(|c| c.k.is_some() && !c.no_interval)
                .map(|c| [c.ci_lo, c.ci_hi]),
            slope: fit.as_ref().map(|f| f.slope),
            slope_se: fit.as_ref().and_then(|f| f.slope_se),
            intercept: fit.as_ref().map(|f| f.intercept),
            flags,
        });
    }
    let empty: Vec<String> = (0..populations.len())
        .filter(|&c| populations[c].n == 0)
        .map(|c| c.to_string())
        .collect();
    if !empty.is_empty() {
        warnings.push(format!(
            "{} of {k} classes {} no event (class {}): the data do not support {k} \
             components; fewer (or --components auto) describe them",
            empty.len(),
            if empty.len() == 1 { "holds" } else { "hold" },
            empty.join(", ")
        ));
    }
    Ok(Analysis {
        measurement: meas.into(),
        events: counts,
        populations,
        mixture: mixture_summary,
        warnings,
        per_event: rows,
        model,
    })
}

/// Events per free parameter of a mixture below which [`analyze`] warns that the fit
/// is not to be relied on. Ten per parameter is the usual rule of thumb for a
/// maximum-likelihood fit; a `k`-component mixture on ln K has `3k − 1` parameters
/// (k means, k sds, k − 1 weights), so 2 components want 50 events and 3 want 80.
pub const MIN_EVENTS_PER_PARAMETER: usize = 10;

/// The warning for a mixture of `k ≥ 2` components fitted to `n` events, fewer than
/// [`MIN_EVENTS_PER_PARAMETER`] per parameter; `None` when there are enough (or one
/// component: its mean and sd are the events' own).
fn few_events_warning(n: usize, k: usize) -> Option<String> {
    let p = 3 * k - 1;
    (k >= 2 && n < MIN_EVENTS_PER_PARAMETER * p).then(|| {
        format!(
            "{n} events for {k} components ({p} free parameters, fewer than \
             {MIN_EVENTS_PER_PARAMETER} events each): the decomposition and the classes' K \
             are not reliable; measure more events, or fit fewer components"
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::measurement::Overrides;
    use crate::simulate::{simulate, Scene};

    /// The deconvolved model's component sd is the population's (issue 15): on
    /// simulated `mixed` scenes with known per-vesicle K, each vesicle class's `lnk_sd`
    /// is within 15 % of the sd of its events' true ln K, where the plain mixture
    /// reports the stiff class at more than twice it. (20 seeds in the seed study of
    /// the closing note; three here to keep the debug build's test short.)
    #[test]
    fn deconvolved_sd_is_the_populations_spread() {
        for seed in 0..3 {
            let sim = simulate(Scene::Mixed, 2000, seed);
            let meas = Measurement::resolve(&sim.meta, &Overrides::default()).unwrap();
            let feats = measure(
                sim.events.iter().map(|e| e.contour.as_slice()),
                meas.pixel_size_um,
            );
            let true_sd = |class: u8| {
                let v: Vec<f64> = sim
                    .events
                    .iter()
                    .filter(|e| e.true_class == class)
                    .map(|e| e.true_k.ln())
                    .collect();
                let m = v.iter().sum::<f64>() / v.len() as f64;
                (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt()
            };
            let run = |mixture| {
                analyze(
                    &feats,
                    &meas,
                    &AnalysisConfig {
                        components: Components::Fixed(3),
                        mixture,
                        ..AnalysisConfig::default()
                    },
                )
                .unwrap()
            };
            let (dc, plain) = (run(MixtureKind::Deconvolved), run(MixtureKind::Plain));
            for class in [1u8, 2] {
                let t = true_sd(class);
                let d = dc.populations[class as usize].lnk_sd;
                assert!(
                    (d / t - 1.0).abs() < 0.15,
                    "seed {seed} class {class}: deconvolved sd {d:.3}, true {t:.3}"
                );
                let measured = dc.populations[class as usize].lnk_sd_measured.unwrap();
                assert!(measured > d, "seed {seed} class {class}: the measured spread {measured:.3} includes the camera's");
            }
            let p = plain.populations[2].lnk_sd;
            assert!(
                p > 1.8 * true_sd(2),
                "seed {seed}: the plain mixture inflates the stiff sd ({p:.3})"
            );
            assert_eq!(dc.mixture.as_ref().unwrap().model, "deconvolved");
        }
    }

    /// `n` events of the `dopc` scene (seed `seed`): its measurement and features.
    fn dopc(n: usize, seed: u64) -> (Measurement, Vec<Result<Measured, ContourError>>) {
        let sim = simulate(Scene::Dopc, n, seed);
        let meas = Measurement::resolve(&sim.meta, &Overrides::default()).unwrap();
        let feats = measure(
            sim.events.iter().map(|e| e.contour.as_slice()),
            meas.pixel_size_um,
        );
        (meas, feats)
    }

    /// A class that no event lands in is said in the warnings, naming it; a scene that
    /// supports its components gets no such warning. Copies of one event all land in
    /// one class, so a two-component deconvolved fit of them has an empty one (the
    /// plain fit reduces itself to one component).
    #[test]
    fn an_empty_class_is_warned_about() {
        let (meas, feats) = dopc(600, 1);
        let cfg = |mixture| AnalysisConfig {
            components: Components::Fixed(2),
            mixture,
            ..AnalysisConfig::default()
        };
        let said = |a: &Analysis| a.warnings.iter().any(|w| w.contains("no event (class"));
        for mixture in [MixtureKind::Deconvolved, MixtureKind::Plain] {
            let full = analyze(&feats, &meas, &cfg(mixture)).unwrap();
            assert!(full.populations.iter().all(|p| p.n > 0), "{mixture:?}");
            assert!(!said(&full), "{mixture:?}: {:?}", full.warnings);
            let first = full
                .per_event
                .iter()
                .position(|r| r.class.is_some())
                .expect("an event used in the fit");
            let copies = vec![feats[first]; 5];
            let a = analyze(&copies, &meas, &cfg(mixture)).unwrap();
            if mixture == MixtureKind::Plain {
                // The plain fit drops a component that collapses: one class, no warning.
                assert_eq!(a.populations.len(), 1, "{:?}", a.populations);
                assert!(!said(&a), "{:?}", a.warnings);
                continue;
            }
            let empty: Vec<usize> = (0..a.populations.len())
                .filter(|&c| a.populations[c].n == 0)
                .collect();
            assert_eq!(empty.len(), 1, "{mixture:?}: {:?}", a.populations);
            let w = a.warnings.iter().find(|w| w.contains("no event")).unwrap();
            assert!(w.contains(&format!("class {}", empty[0])), "{w}");
        }
    }

    /// No events at all: the error says the input has none, not "0 read; rejected: ".
    #[test]
    fn no_events_says_so() {
        let (meas, feats) = dopc(5, 1);
        let e = analyze(&[], &meas, &AnalysisConfig::default()).unwrap_err();
        assert!(matches!(e, AnalysisError::NoEvents { total: 0, .. }));
        assert_eq!(
            e.to_string(),
            "no event passed the filters: the input has no events"
        );
        let cfg = AnalysisConfig {
            filters: Filters {
                area_um: (0.0, 1.0),
                ..Filters::default()
            },
            ..AnalysisConfig::default()
        };
        let e = analyze(&feats, &meas, &cfg).unwrap_err().to_string();
        assert!(
            e.starts_with("no event passed the filters (5 read; rejected: area 5)"),
            "{e}"
        );
    }

    /// Most events outside the laws' Â range (events of a 20 µm channel analysed as of
    /// 40 µm, or as of 0.02 µm: a unit slip) are warned about, with the A range the
    /// channel width means; the same events at their own 20 µm are not. At 0.02 µm
    /// ln K runs into the thousands: the direct K has no value (`null`, "-"), never an
    /// infinite one, and every number that has one is finite.
    #[test]
    fn a_channel_width_that_puts_most_events_outside_the_law_is_warned_about() {
        let (meas, feats) = dopc(400, 3);
        let said = |a: &Analysis| a.warnings.iter().find(|w| w.contains("A/L²")).cloned();
        let own = analyze(&feats, &meas, &AnalysisConfig::default()).unwrap();
        assert_eq!(said(&own), None, "{:?}", own.warnings);
        let at = |l: f64| {
            let m = Measurement {
                channel_width_um: l,
                ..meas
            };
            analyze(&feats, &m, &AnalysisConfig::default()).unwrap()
        };
        let wide = at(40.0);
        let w = said(&wide).expect("warned at 40 µm");
        // 0.12·40² = 192 and 0.56·40² = 896 µm²; the events have A ≤ 225 µm².
        let n = wide.events.used;
        let outside = wide
            .per_event
            .iter()
            .filter(|r| r.reject.is_none())
            .filter(|r| r.measured.unwrap().area_um < 192.0)
            .count();
        assert!(2 * outside > n, "{outside} of {n}");
        assert!(
            w.starts_with(&format!("{outside} of {n} used events"))
                && w.contains("A outside 192–896 µm² in a 40 µm channel"),
            "{w}"
        );
        let slip = at(0.02);
        let w = said(&slip).expect("warned at 0.02 µm");
        assert!(w.contains("A outside 0.000048–0.000224 µm²"), "{w}");
        for p in &slip.populations {
            assert!(p.lnk_mean > 1000.0, "{}", p.lnk_mean);
            assert_eq!((p.k_direct_median, p.k_direct_mean), (None, None));
            for v in [Some(p.lnk_sd), p.lnk_sd_measured, p.k_collective] {
                assert!(v.is_none_or(f64::is_finite), "{p:?}");
            }
        }
    }

    /// A mixture fitted to fewer than ten events per parameter is warned about, with
    /// the count of events and parameters; one with enough (or one component) is not.
    /// The boundary is the rule's: 3k − 1 parameters, 50 events for 2 components.
    #[test]
    fn a_fit_to_few_events_is_warned_about() {
        let (meas, feats) = dopc(600, 2);
        let said = |a: &Analysis| {
            a.warnings
                .iter()
                .find(|w| w.contains("free parameters"))
                .cloned()
        };
        let mut warned = 0;
        for mixture in [MixtureKind::Deconvolved, MixtureKind::Plain] {
            let cfg = |k| AnalysisConfig {
                components: Components::Fixed(k),
                mixture,
                ..AnalysisConfig::default()
            };
            let full = analyze(&feats, &meas, &cfg(2)).unwrap();
            assert!(said(&full).is_none(), "{mixture:?}: {:?}", full.warnings);
            let a = analyze(&feats[..40], &meas, &cfg(2)).unwrap();
            let n = a.mixture.as_ref().unwrap().n_fit;
            assert!(n < 50, "{n}");
            if a.populations.len() == 2 {
                let w = said(&a).unwrap_or_else(|| panic!("{mixture:?}: {:?}", a.warnings));
                assert!(
                    w.contains(&format!("{n} events for 2 components (5 free")),
                    "{w}"
                );
                warned += 1;
            }
            let one = analyze(&feats[..40], &meas, &cfg(1)).unwrap();
            assert!(said(&one).is_none(), "{:?}", one.warnings);
        }
        assert!(warned >= 1, "no fit kept two classes on 40 events");
        assert!(few_events_warning(49, 2).is_some());
        assert_eq!(few_events_warning(50, 2), None);
        assert!(few_events_warning(79, 3)
            .unwrap()
            .contains("8 free parameters"));
        assert_eq!(few_events_warning(80, 3), None);
        assert_eq!(few_events_warning(3, 1), None);
    }
}
