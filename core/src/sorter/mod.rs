//! The live sorter: one [`SortDecision`] per [`ContourEvent`], and running population
//! statistics, independent of any transport.
//!
//! ```text
//!            ┌──────────────── critical path (Sorter::decide) ───────────────┐
//! event ──▶ validate ─▶ features ─▶ pixelation ─▶ ln K ─▶ posterior ─▶ policy ─▶ decision
//!            └───────────────────────────────────────────────────────────────┘
//!                                   then, off the critical path (Sorter::learn):
//!                                   online mixture update, per-class running fit,
//!                                   running direct-law median
//! ```
//!
//! The transport loop (`serve`, in the `guvsort-service` crate) calls [`Sorter::decide`], publishes the decision, and
//! only then calls [`Sorter::learn`] with the [`Learn`] token `decide` returned. Nothing
//! on the critical path allocates once the sorter is built: the contour buffer, the
//! feature extractor's hull buffers and the warm-up buffers are sized at start-up.
//!
//! # Every event gets exactly one decision
//! `decide` returns a decision for every event it is given, whatever its content: an
//! unknown measurement, a wrong version, too many points, a degenerate contour all get a
//! `Reject` decision with their reason code. The counters ([`Counters`]) count every
//! decision by reason, and the transport loop counts what it loses by drop reason, so
//! that `events_in == decisions + drops` holds at every report.
//!
//! # Warm-up
//! The first `warmup.events` accepted events get `NoSort`/`WARMUP`; their ln K values are
//! kept in a buffer allocated at start. When it is full, a batch EM fit
//! ([`crate::mixture::fit`]) gives the starting model of the online mixture (this one
//! step allocates and takes a few milliseconds; events arriving meanwhile queue in the
//! transport). A prior model (the `analyze --json` of a calibration run) skips the
//! warm-up, and so does a persisted state.
//!
//! # Persisted state
//! [`Sorter::snapshot`] and [`Sorter::restore`] ([`state`]) carry the learned state —
//! online mixture, per-class running fits and histograms, warm-up buffer, cumulative
//! counters — across a restart (`serve --state PATH`); the format is documented field
//! by field in [`state`].
//!
//! # Clocks
//! `recv_ns`/`send_ns` and the deadline use `CLOCK_MONOTONIC` ([`monotonic_ns`]), which
//! on Linux is shared by all processes of a machine, so a replayer or gate on the same
//! host can compare it with its own reading.

pub mod config;
pub mod refit;
pub mod state;

pub use config::SorterConfig;

use crate::analysis::Measured;
use crate::features::{FeatureExtractor, Features};
use crate::geometry::Point;
use crate::measurement::{Measurement, MetaError, Overrides, RawMeta};
use crate::mixture::model::{fit_events, FitEvent, MixtureKind};
use crate::mixture::{self, DeconvOptions, DeformObs, Gmm, OnlineGmm, MAX_COMPONENTS};
use crate::physics::{pixelation_offset, LawFlags};
use crate::policy::Classification;
use crate::population::{self, HistogramMedian, RunningLineFit};
use config::{AcquisitionClock, MeasurementSection};
use guvsort_proto::{
    class_flags, decision_flags, measurement_fields, status_flags, ClassStats, ContourEvent,
    DropReason, MeasurementField, MeasurementInfo, MeasurementState, MeasurementStatus,
    PopulationReport, ReasonCode, SortDecision, Verdict, MAX_CLASSES, MAX_POINTS, PROTO_VERSION,
};
use refit::{FitSpec, ModelArrays, ModelChangeInfo, ResEvent, Reservoir};

// The K law's flags travel in SortDecision.flags from bit 8 (`decide` shifts them).
const _: () = assert!(
    LawFlags::OUTSIDE_LAW_RANGE.0 << 8 == decision_flags::LAW_OUTSIDE_RANGE
        && LawFlags::STIFF_CENSORED.0 << 8 == decision_flags::LAW_STIFF_CENSORED
);

pub use crate::wire::{monotonic_ns, raw_meta};

/// The [`measurement_fields`] bits of the items `o` sets.
fn set_fields(o: &Overrides) -> u32 {
    use measurement_fields as f;
    [
        (o.pixel_size_um.is_some(), f::PIXEL_SIZE_UM),
        (o.flow_rate_ul_s.is_some(), f::FLOW_RATE_UL_S),
        (o.channel_width_um.is_some(), f::CHANNEL_WIDTH_UM),
        (o.medium.is_some(), f::MEDIUM),
        (o.temperature_c.is_some(), f::TEMPERATURE_C),
        (o.viscosity_mpa_s.is_some(), f::VISCOSITY_MPA_S),
    ]
    .into_iter()
    .filter(|(set, _)| *set)
    .fold(0, |a, (_, b)| a | b)
}

/// The names of the [`measurement_fields`] bits set in `bits`, e.g. `"temperature_c"`.
pub fn field_names(bits: u32) -> Vec<&'static str> {
    guvsort_proto::MEASUREMENT_FIELDS
        .iter()
        .filter(|b| u64::from(bits) & b.value != 0)
        .map(|b| field_key(b.name))
        .collect()
}

fn field_key(upper: &'static str) -> &'static str {
    match upper {
        "PIXEL_SIZE_UM" => "pixel_size_um",
        "FLOW_RATE_UL_S" => "flow_rate_ul_s",
        "CHANNEL_WIDTH_UM" => "channel_width_um",
        "MEDIUM" => "medium",
        "TEMPERATURE_C" => "temperature_c",
        _ => "viscosity_mpa_s",
    }
}

/// A measurement the sorter refused: the field and a message naming the
/// `MeasurementInfo` field and the scene-config key that would fix it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Rejection {
    /// The field.
    pub field: MeasurementField,
    /// Why, ≤ [`guvsort_proto::STATUS_MESSAGE_LEN`] bytes.
    pub message: String,
}

/// Where a measurement's values came from: [`measurement_fields`] bits.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Provenance {
    /// Replaced by `measurement.overrides`.
    pub overridden: u32,
    /// Filled in by `measurement.defaults` (the acquisition sent NaN / medium 0).
    pub defaulted: u32,
}

/// Resolves what `info` announces with the scene's `[measurement]` rules: defaults fill
/// in what is unknown (NaN, medium 0), overrides replace. A viscosity default is used
/// only where the viscosity cannot be computed (medium or temperature unknown).
///
/// # Errors
/// A [`Rejection`] naming the field and the config key.
pub fn resolve_measurement(
    info: &MeasurementInfo,
    rules: &MeasurementSection,
) -> Result<(Measurement, Provenance), Rejection> {
    use measurement_fields as f;
    if info.version != PROTO_VERSION {
        return Err(Rejection { field: MeasurementField::VERSION, message: format!("MeasurementInfo version {} but this sorter speaks version {PROTO_VERSION}: update the client to the layout of `guvsort proto --layout`", info.version) });
    }
    let d = &rules.defaults;
    let mut raw = raw_meta(info);
    let mut defaulted = 0;
    let fill = |slot: &mut Option<f64>, default: Option<f64>, bit: u32| -> u32 {
        if slot.is_none() && default.is_some() {
            *slot = default;
            bit
        } else {
            0
        }
    };
    defaulted |= fill(&mut raw.pixel_size_um, d.pixel_size_um, f::PIXEL_SIZE_UM);
    defaulted |= fill(&mut raw.flow_rate_ul_s, d.flow_rate_ul_s, f::FLOW_RATE_UL_S);
    defaulted |= fill(
        &mut raw.channel_width_um,
        d.channel_width_um,
        f::CHANNEL_WIDTH_UM,
    );
    defaulted |= fill(&mut raw.temperature_c, d.temperature_c, f::TEMPERATURE_C);
    if raw.medium.is_none() && d.medium.is_some() {
        raw.medium.clone_from(&d.medium);
        defaulted |= f::MEDIUM;
    }
    if raw.medium.is_none() || raw.temperature_c.is_none() {
        defaulted |= fill(
            &mut raw.viscosity_mpa_s,
            d.viscosity_mpa_s,
            f::VISCOSITY_MPA_S,
        );
    }
    let overridden = set_fields(&rules.overrides);
    // An overridden item is not "defaulted", whatever the acquisition sent.
    let defaulted = defaulted & !overridden;
    let meas = Measurement::resolve(&raw, &rules.overrides)
        .map_err(|e| rejection(&e, &raw, overridden))?;
    Ok((
        meas,
        Provenance {
            overridden,
            defaulted,
        },
    ))
}

fn rejection(e: &MetaError, raw: &RawMeta, overridden: u32) -> Rejection {
    use measurement_fields as f;
    let (attribute, value, why) = match e {
        MetaError::Missing { attribute, .. } => (*attribute, None, ""),
        MetaError::Invalid {
            attribute,
            value,
            why,
            ..
        } => (*attribute, Some(value.as_str()), *why),
    };
    let (field, key, bit) = match attribute {
        "imaging:pixel size" => (
            MeasurementField::PIXEL_SIZE_UM,
            "pixel_size_um",
            f::PIXEL_SIZE_UM,
        ),
        "setup:flow rate" => (
            MeasurementField::FLOW_RATE_UL_S,
            "flow_rate_ul_s",
            f::FLOW_RATE_UL_S,
        ),
        "setup:channel width" => (
            MeasurementField::CHANNEL_WIDTH_UM,
            "channel_width_um",
            f::CHANNEL_WIDTH_UM,
        ),
        "setup:medium" => (MeasurementField::MEDIUM, "medium", f::MEDIUM),
        "setup:temperature" => (
            MeasurementField::TEMPERATURE_C,
            "temperature_c",
            f::TEMPERATURE_C,
        ),
        _ => (
            MeasurementField::VISCOSITY_MPA_S,
            "viscosity_mpa_s",
            f::VISCOSITY_MPA_S,
        ),
    };
    let source = if overridden & bit != 0 {
        format!("measurement.overrides.{key}")
    } else {
        format!("MeasurementInfo.{key}")
    };
    let message = match value {
        None if field == MeasurementField::TEMPERATURE_C => format!("temperature_c is NaN and the viscosity must be computed from medium {}: announce temperature_c or viscosity_mpa_s, or set measurement.defaults.temperature_c", raw.medium.as_deref().unwrap_or("?")),
        None if field == MeasurementField::MEDIUM => "medium is 0 (unknown) and viscosity_mpa_s is NaN: announce one, or set measurement.defaults.medium (with temperature_c) or measurement.defaults.viscosity_mpa_s".to_owned(),
        None => format!("{key} is NaN (unknown): announce it, or set measurement.defaults.{key}"),
        Some(v) => format!("{source} = {v} is not valid ({why}); fix it or set measurement.overrides.{key}"),
    };
    Rejection { field, message }
}

/// The [`MeasurementStatus`] for a measurement `info` announced: accepted with its
/// effective values, or rejected with the field and why.
pub fn measurement_status(
    info: &MeasurementInfo,
    result: &Result<(Measurement, Provenance), Rejection>,
) -> MeasurementStatus {
    match result {
        Ok((m, p)) => {
            let mut st = MeasurementStatus::new(
                info.measurement_id,
                MeasurementState::ACCEPTED,
                MeasurementField::NONE,
            );
            st.pixel_size_um = m.pixel_size_um;
            st.flow_rate_ul_s = m.flow_rate_ul_s;
            st.channel_width_um = m.channel_width_um;
            st.viscosity_mpa_s = m.viscosity_mpa_s;
            if let Some(t) = m.temperature_c {
                st.temperature_c = t;
                st.flags |= status_flags::HAS_TEMPERATURE;
            }
            if let crate::measurement::ViscositySource::Model { extrapolated, .. } =
                m.viscosity_source
            {
                st.flags |= status_flags::VISCOSITY_FROM_MEDIUM;
                if extrapolated {
                    st.flags |= status_flags::VISCOSITY_EXTRAPOLATED;
                }
            }
            st.overridden = p.overridden;
            st.defaulted = p.defaulted;
            let mut text = format!("accepted: viscosity {:.4} mPa*s", m.viscosity_mpa_s);
            if p.overridden != 0 {
                text.push_str(&format!(
                    "; measurement.overrides: {}",
                    field_names(p.overridden).join(", ")
                ));
            }
            if p.defaulted != 0 {
                text.push_str(&format!(
                    "; measurement.defaults: {}",
                    field_names(p.defaulted).join(", ")
                ));
            }
            st.set_message(&text);
            st.time_ns = monotonic_ns();
            st
        }
        Err(r) => {
            let mut st =
                MeasurementStatus::new(info.measurement_id, MeasurementState::REJECTED, r.field);
            st.set_message(&r.message);
            st.time_ns = monotonic_ns();
            st
        }
    }
}

/// Decision and drop counters. `events_in == decided() + dropped()` is the invariant
/// the service keeps.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Counters {
    pub events_in: u64,
    pub decisions: [u64; guvsort_proto::MAX_REASONS],
    pub drops: [u64; guvsort_proto::MAX_DROP_REASONS],
    /// Sorted / not sorted / rejected.
    pub verdicts: [u64; 3],
}

impl Counters {
    pub fn decided(&self) -> u64 {
        self.decisions.iter().sum()
    }
    pub fn dropped(&self) -> u64 {
        self.drops.iter().sum()
    }
    pub fn drop(&mut self, r: DropReason, n: u64) {
        self.drops[r.code() as usize] += n;
    }
}

/// What [`Sorter::learn`] needs of a decided event (a small `Copy` token).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Learn {
    kind: LearnKind,
    ln_k: f64,
    area_um: f64,
    deform_corrected: f64,
    censored: bool,
    class: usize,
    posterior: f64,
    /// The measured D with its error (the deconvolved model's observation).
    obs: DeformObs,
    /// The deconvolved posteriors `decide` computed, and the model they were computed
    /// under (`(model epoch, online updates)`): `learn` reuses them when the model is
    /// still that one instead of computing them a second time.
    post: OnlinePost,
    post_at: Option<(u64, u64)>,
}

/// An event's deconvolved posteriors under one online model: responsibilities and the
/// posterior mean and variance of its true ln K per component.
#[derive(Debug, Clone, Copy, PartialEq)]
struct OnlinePost {
    q: [f64; MAX_COMPONENTS],
    eu: [f64; MAX_COMPONENTS],
    vu: [f64; MAX_COMPONENTS],
}

const NO_POST: OnlinePost = OnlinePost {
    q: [0.0; MAX_COMPONENTS],
    eu: [0.0; MAX_COMPONENTS],
    vu: [0.0; MAX_COMPONENTS],
};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum LearnKind {
    /// Nothing to learn (rejected or not a vesicle).
    Nothing,
    /// A warm-up event to buffer.
    Warmup,
    /// An event classified by the online model.
    Online,
    /// An event decided without a mixture.
    NoMixture,
}

const NOTHING: Learn = Learn {
    kind: LearnKind::Nothing,
    ln_k: 0.0,
    area_um: 0.0,
    deform_corrected: 0.0,
    censored: false,
    class: 0,
    posterior: 0.0,
    obs: DeformObs {
        d: 0.0,
        b: 1.0,
        c: 0.0,
        sd_d: 1.0,
    },
    post: NO_POST,
    post_at: None,
};

/// Per-class running statistics.
#[derive(Debug, Clone)]
struct ClassPop {
    n: u64,
    line: RunningLineFit,
    median: HistogramMedian,
}

/// Warm-up events, in buffers sized at start-up.
struct WarmupBuf {
    ev: Vec<Learn>,
}

impl WarmupBuf {
    fn new(n: usize) -> Self {
        WarmupBuf {
            ev: Vec::with_capacity(n),
        }
    }
    fn fit_events(&self) -> Vec<FitEvent> {
        self.ev.iter().map(Learn::fit_event).collect()
    }
}

impl Learn {
    fn fit_event(&self) -> FitEvent {
        FitEvent {
            ln_k: self.ln_k,
            censored: self.censored,
            obs: self.obs,
        }
    }
    fn res_event(&self) -> ResEvent {
        ResEvent {
            fit: self.fit_event(),
            area_um: self.area_um,
            deform_corrected: self.deform_corrected,
        }
    }
}

/// The online model's classification of one event (no allocation): plain — the
/// measured ln K, censored events to the stiffest class; deconvolved — the measured D
/// with its error (its posteriors are left in `post` for the update).
fn classify_online(
    g: &OnlineGmm,
    kind: MixtureKind,
    ln_k: f64,
    censored: bool,
    obs: &DeformObs,
    post: &mut OnlinePost,
) -> (usize, f64) {
    match kind {
        MixtureKind::Plain if censored => {
            let n = g.n_components();
            g.censored_posterior(ln_k, &mut post.q);
            (n - 1, post.q[n - 1])
        }
        MixtureKind::Plain => g.posterior(ln_k, &mut post.q),
        MixtureKind::Deconvolved => {
            g.posterior_deconv(obs, &mut post.q, &mut post.eu, &mut post.vu)
        }
    }
}

/// The online update with one event (plain: censored events do not update). `post`:
/// the event's deconvolved posteriors under the current parameters, when known.
fn update_online(g: &mut OnlineGmm, kind: MixtureKind, l: &Learn, post: Option<&OnlinePost>) {
    match kind {
        MixtureKind::Plain if l.censored => {}
        MixtureKind::Plain => {
            g.update(l.ln_k);
        }
        MixtureKind::Deconvolved => match post {
            Some(p) => g.apply_deconv(&p.q, &p.eu, &p.vu),
            None => {
                g.update_deconv(&l.obs);
            }
        },
    }
}

/// Adds one event to a class's running statistics.
fn add_point(
    classes: &mut [ClassPop],
    class: usize,
    area_um: f64,
    deform_corrected: f64,
    ln_k: f64,
    w: f64,
) {
    if let Some(c) = classes.get_mut(class) {
        c.n += 1;
        c.line.update(area_um, deform_corrected, w);
        c.median.update(ln_k);
    }
}

enum Model {
    Warmup(WarmupBuf),
    /// The warm-up fit runs on its own thread; events meanwhile get `WARMUP` and are
    /// kept (up to the warm-up size) to be learned when the model arrives.
    Fitting {
        fitted: WarmupBuf,
        during: WarmupBuf,
        rx: crossbeam_channel::Receiver<Result<Gmm, mixture::MixtureError>>,
    },
    Online(Box<OnlineGmm>),
    Disabled,
}

/// Why the sorter could not start or take a measurement.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ServiceError {
    #[error("measurement {id}: {message}")]
    Measurement {
        id: u32,
        field: MeasurementField,
        message: String,
    },
    #[error("measurement {id}: version {got}, this sorter speaks version {PROTO_VERSION}")]
    Version { id: u32, got: u16 },
    #[error("mixture: {0}")]
    Mixture(#[from] mixture::MixtureError),
    #[error("config: {0}")]
    Config(#[from] config::ConfigError),
    /// The background refit's thread could not start or ended.
    #[error("refit: {0}")]
    Refit(String),
}

struct KnownMeasurement {
    id: u32,
    meas: Measurement,
    ln_scale: f64,
    /// Highest event index decided so far.
    last_index: Option<u64>,
    /// ROI width and height the acquisition declared (0 = not declared): points
    /// outside it are a broken contour.
    roi: (u16, u16),
    /// Which values `[measurement]` overrode or filled in (announced in the reports).
    provenance: Provenance,
}

/// The per-event pipeline and its state.
pub struct Sorter {
    cfg: SorterConfig,
    measurements: Vec<KnownMeasurement>,
    fx: FeatureExtractor,
    contour: Vec<Point>,
    model: Model,
    classes: Vec<ClassPop>,
    counters: Counters,
    reports: u64,
    current_measurement: u32,
    /// Shape features of the last event [`Sorter::decide`] computed them for.
    last_features: Option<Features>,
    refit: RefitState,
    /// Counts the online models this sorter has had (warm-up ends, adoptions): with
    /// the model's update count it tells `learn` whether `decide`'s posteriors are
    /// still current.
    model_epoch: u64,
}

/// The background refit's state ([`refit`]).
struct RefitState {
    reservoir: Reservoir,
    /// The snapshot buffer, here when no refit is running.
    spare: Option<refit::Snapshot>,
    worker: Option<refit::Worker>,
    /// Events that reached the mixture (warm-up and online).
    accepted: u64,
    /// The accepted count at which the next refit is due (0: none scheduled).
    next_at: u64,
    /// Refits run, changes adopted, the last change.
    runs: u64,
    changes: u64,
    /// Refits that re-anchored the online model in the same decomposition.
    reanchors: u64,
    last_change: Option<ModelChangeInfo>,
    /// Gain of the last refit that ran (nats), adopted or not.
    last_gain: Option<f64>,
}

impl Sorter {
    /// A sorter that warms up on its first events, or starts from `prior` (a model with
    /// labels in class order, e.g. from `analyze --json` or a persisted state).
    ///
    /// # Errors
    /// [`ServiceError::Config`] for an invalid configuration.
    pub fn new(cfg: SorterConfig, prior: Option<Gmm>) -> Result<Sorter, ServiceError> {
        cfg.validate()?;
        let model = if !cfg.stages.mixture {
            Model::Disabled
        } else if let Some(g) = prior {
            Model::Online(Box::new(OnlineGmm::from_model(&g, cfg.mixture.online)?))
        } else {
            Model::Warmup(WarmupBuf::new(cfg.warmup.events))
        };
        let n_classes = match &model {
            Model::Online(g) => g.n_components(),
            _ => 1,
        };
        let spec = FitSpec::of(&cfg);
        let worker = if cfg.refit.enabled && cfg.refit.background && cfg.stages.mixture {
            Some(
                refit::Worker::start(spec, cfg.refit.nice)
                    .map_err(|e| ServiceError::Refit(format!("cannot start its thread: {e}")))?,
            )
        } else {
            None
        };
        let next_at = if matches!(model, Model::Online(_)) {
            cfg.warmup.events as u64
        } else {
            0
        };
        let refit = RefitState {
            reservoir: Reservoir::new(cfg.refit.reservoir),
            spare: Some(refit::Snapshot::with_capacity(cfg.refit.reservoir)),
            worker,
            accepted: 0,
            next_at,
            runs: 0,
            changes: 0,
            reanchors: 0,
            last_change: None,
            last_gain: None,
        };
        let mut s = Sorter {
            refit,
            fx: FeatureExtractor::with_capacity(MAX_POINTS),
            contour: Vec::with_capacity(MAX_POINTS),
            measurements: Vec::with_capacity(16),
            classes: Vec::new(),
            counters: Counters::default(),
            reports: 0,
            current_measurement: 0,
            last_features: None,
            model_epoch: 0,
            model,
            cfg,
        };
        s.reset_classes(n_classes);
        Ok(s)
    }

    fn reset_classes(&mut self, n: usize) {
        // The forgetting factor was validated with the config.
        let phi = self.cfg.population.forgetting;
        self.classes = (0..n.max(1))
            .map(|_| ClassPop {
                n: 0,
                line: RunningLineFit::new(phi)
                    .unwrap_or_else(|_| RunningLineFit::new(1.0).expect("φ = 1 is valid")),
                median: HistogramMedian::for_ln_k(),
            })
            .collect();
    }

    pub fn config(&self) -> &SorterConfig {
        &self.cfg
    }

    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// Counts `n` events lost before they reached [`Sorter::decide`] (they count as
    /// received).
    pub fn count_drop(&mut self, r: DropReason, n: u64) {
        self.counters.events_in += n;
        self.counters.drop(r, n);
    }

    /// The current mixture model (`None` while warming up or without a mixture stage).
    pub fn model(&self) -> Option<Gmm> {
        match &self.model {
            Model::Online(g) => Some(g.model()),
            _ => None,
        }
    }

    /// The shape features (uncorrected, Shape-In convention) of the event the last
    /// [`Sorter::decide`] call was given; `None` when that event was rejected before its
    /// features were computed (unknown measurement, version, too many points, duplicate
    /// index, degenerate contour). A copy kept in the sorter: no allocation. For the
    /// recorder, which stores them with the decision.
    pub fn last_features(&self) -> Option<&Features> {
        self.last_features.as_ref()
    }

    /// The resolved metadata of the measurement the last report is about (the one last
    /// announced), if it was accepted.
    pub fn current_measurement(&self) -> Option<&Measurement> {
        self.measurements
            .iter()
            .find(|m| m.id == self.current_measurement)
            .map(|m| &m.meas)
    }

    /// `ln_scale` (viscosity, flow rate, channel width) of [`Sorter::current_measurement`].
    pub fn current_ln_scale(&self) -> Option<f64> {
        self.measurements
            .iter()
            .find(|m| m.id == self.current_measurement)
            .map(|m| m.ln_scale)
    }

    /// Each class's running collective fit D = slope·A + intercept (A in µm²), in class
    /// order as in [`Sorter::report`]; `None` while a class has no fit. Not on the wire
    /// (the report layout stays as it is); the in-process dashboard draws these lines.
    pub fn class_lines(&self) -> Vec<Option<(f64, f64)>> {
        self.classes
            .iter()
            .take(MAX_CLASSES)
            .map(|c| c.line.fit().map(|f| (f.slope, f.intercept)))
            .collect()
    }

    /// Whether the warm-up is over (or not needed).
    pub fn warmed_up(&self) -> bool {
        !matches!(self.model, Model::Warmup(_) | Model::Fitting { .. })
    }

    /// Takes (or updates) a measurement's metadata, with `overrides` replacing what it
    /// announces and no defaults. Events of a measurement the sorter has not been told
    /// about (or refused) are rejected with `UNKNOWN_MEASUREMENT`. The serve loop uses
    /// [`Sorter::announce`], which applies the scene's `[measurement]` rules and answers
    /// with a status.
    ///
    /// # Errors
    /// A version mismatch or invalid metadata (the measurement stays unknown).
    pub fn on_measurement(
        &mut self,
        info: &MeasurementInfo,
        overrides: &Overrides,
    ) -> Result<&Measurement, ServiceError> {
        let rules = MeasurementSection {
            defaults: Overrides::default(),
            overrides: overrides.clone(),
        };
        match resolve_measurement(info, &rules) {
            Ok((meas, p)) => Ok(self.take_measurement(info, meas, p)),
            Err(r) if r.field == MeasurementField::VERSION => Err(ServiceError::Version {
                id: info.measurement_id,
                got: info.version,
            }),
            Err(r) => Err(ServiceError::Measurement {
                id: info.measurement_id,
                field: r.field,
                message: r.message,
            }),
        }
    }

    /// Takes (or updates) a measurement with the scene's `[measurement]` defaults and
    /// overrides, and returns the [`MeasurementStatus`] to publish. A rejected
    /// measurement stays (or becomes) unknown: its events get `UNKNOWN_MEASUREMENT`.
    pub fn announce(&mut self, info: &MeasurementInfo) -> (MeasurementStatus, Option<Measurement>) {
        let result = resolve_measurement(info, &self.cfg.measurement);
        let status = measurement_status(info, &result);
        match result {
            Ok((meas, p)) => (status, Some(*self.take_measurement(info, meas, p))),
            Err(_) => {
                // A refused update must not leave the old values in use silently.
                self.measurements.retain(|m| m.id != info.measurement_id);
                (status, None)
            }
        }
    }

    fn take_measurement(
        &mut self,
        info: &MeasurementInfo,
        meas: Measurement,
        provenance: Provenance,
    ) -> &Measurement {
        let ln_scale = meas.ln_scale();
        let id = info.measurement_id;
        self.current_measurement = id;
        let roi = (info.roi_width, info.roi_height);
        let pos = match self.measurements.iter().position(|m| m.id == id) {
            Some(i) => {
                let m = &mut self.measurements[i];
                (m.meas, m.ln_scale, m.roi, m.provenance) = (meas, ln_scale, roi, provenance);
                i
            }
            None => {
                self.measurements.push(KnownMeasurement {
                    id,
                    meas,
                    ln_scale,
                    last_index: None,
                    roi,
                    provenance,
                });
                self.measurements.len() - 1
            }
        };
        &self.measurements[pos].meas
    }

    fn finish(
        &mut self,
        mut d: SortDecision,
        verdict: Verdict,
        reason: ReasonCode,
        recv_ns: u64,
    ) -> SortDecision {
        // The vesicle's age is what matters to the gate: count from its acquisition
        // timestamp when that is this host's CLOCK_MONOTONIC (and set), else from receipt.
        let since = match self.cfg.transport.acquisition_clock {
            AcquisitionClock::Monotonic if d.acq_timestamp_ns != 0 => d.acq_timestamp_ns,
            _ => recv_ns,
        };
        let (verdict, reason) = if self.cfg.policy.deadline_us > 0
            && verdict != Verdict::Reject
            && monotonic_ns().saturating_sub(since) > self.cfg.policy.deadline_us * 1000
        {
            (self.cfg.policy.fail_safe.verdict(), ReasonCode::DEADLINE)
        } else {
            (verdict, reason)
        };
        d.verdict = verdict.code();
        d.reason = reason.code();
        self.counters.decisions[reason.code() as usize] += 1;
        self.counters.verdicts[verdict.code() as usize] += 1;
        d.send_ns = monotonic_ns();
        d
    }

    /// Decides one event. Always returns a decision; the [`Learn`] token goes to
    /// [`Sorter::learn`] after the decision has been published.
    pub fn decide(&mut self, ev: &ContourEvent, recv_ns: u64) -> (SortDecision, Learn) {
        self.counters.events_in += 1;
        self.last_features = None;
        let mut d = SortDecision::new(ev, Verdict::Reject, ReasonCode::REJECT_CONTOUR);
        d.recv_ns = recv_ns;
        if ev.version != PROTO_VERSION {
            return (
                self.finish(d, Verdict::Reject, ReasonCode::REJECT_VERSION, recv_ns),
                NOTHING,
            );
        }
        let Some(mi) = self
            .measurements
            .iter()
            .position(|m| m.id == ev.measurement_id)
        else {
            return (
                self.finish(d, Verdict::Reject, ReasonCode::UNKNOWN_MEASUREMENT, recv_ns),
                NOTHING,
            );
        };
        if ev.n_points as usize > MAX_POINTS {
            return (
                self.finish(
                    d,
                    Verdict::Reject,
                    ReasonCode::REJECT_TOO_MANY_POINTS,
                    recv_ns,
                ),
                NOTHING,
            );
        }
        {
            let km = &mut self.measurements[mi];
            if km.last_index.is_some_and(|l| ev.event_index <= l) {
                return (
                    self.finish(d, Verdict::Reject, ReasonCode::DUPLICATE_INDEX, recv_ns),
                    NOTHING,
                );
            }
            km.last_index = Some(ev.event_index);
        }
        let (meas, ln_scale, (roi_w, roi_h)) = (
            self.measurements[mi].meas,
            self.measurements[mi].ln_scale,
            self.measurements[mi].roi,
        );
        // The points, and their largest coordinates for the ROI check.
        let (x_max, y_max) = crate::wire::widen_points(ev.points(), &mut self.contour);
        if roi_w > 0 && roi_h > 0 && (x_max >= roi_w || y_max >= roi_h) {
            // Outside the declared ROI: not a contour the camera could have traced.
            return (
                self.finish(d, Verdict::Reject, ReasonCode::REJECT_CONTOUR, recv_ns),
                NOTHING,
            );
        }
        let f = match self.fx.compute(&self.contour, meas.pixel_size_um) {
            Ok(f) => f,
            Err(_) => {
                return (
                    self.finish(d, Verdict::Reject, ReasonCode::REJECT_CONTOUR, recv_ns),
                    NOTHING,
                )
            }
        };
        self.last_features = Some(f);
        let m = Measured::from(&f);
        let dc = if self.cfg.stages.pixelation_correction {
            f.deform - pixelation_offset(f.area_um, meas.pixel_size_um)
        } else {
            f.deform
        };
        let k = self
            .cfg
            .laws
            .direct
            .ln_k(dc, f.area_um, meas.channel_width_um, ln_scale);
        d.ln_k = k.ln_k;
        d.deform_corrected = dc as f32;
        d.area_um = f.area_um as f32;
        d.flags = decision_flags::HAS_LN_K
            | decision_flags::HAS_DEFORM
            | decision_flags::HAS_AREA
            | (k.flags.0 << 8);
        if let Some(reason) = self.cfg.policy.gate(&m, dc) {
            return (self.finish(d, Verdict::Reject, reason, recv_ns), NOTHING);
        }
        let censored = k.flags.contains(LawFlags::STIFF_CENSORED);
        let sd_d = crate::physics::resolution::deform_sd(
            f.area_um,
            meas.pixel_size_um,
            self.cfg.mixture.shape_sd,
        );
        // Features are finite with area > 0, so the observation always exists; the
        // fallback only keeps this total.
        let obs = DeformObs::new(
            &self.cfg.laws.direct,
            dc,
            f.area_um,
            meas.channel_width_um,
            ln_scale,
            sd_d,
        )
        .unwrap_or(NOTHING.obs);
        let mut learn = Learn {
            kind: LearnKind::NoMixture,
            ln_k: k.ln_k,
            area_um: f.area_um,
            deform_corrected: dc,
            censored,
            class: 0,
            posterior: 1.0,
            obs,
            post: NO_POST,
            post_at: None,
        };
        let classification = match &self.model {
            Model::Warmup(_) | Model::Fitting { .. } => {
                learn.kind = LearnKind::Warmup;
                Classification::Warmup
            }
            Model::Disabled => Classification::None,
            Model::Online(g) => {
                let n = g.n_components();
                let (class, p) = classify_online(
                    g,
                    self.cfg.mixture.model,
                    k.ln_k,
                    censored,
                    &obs,
                    &mut learn.post,
                );
                learn.post_at = Some((self.model_epoch, g.n_updates()));
                learn.kind = LearnKind::Online;
                learn.class = class;
                learn.posterior = p;
                d.class = class as i8;
                d.posterior = p as f32;
                d.flags |= decision_flags::HAS_POSTERIOR;
                Classification::Class {
                    class,
                    posterior: p,
                    n_classes: n,
                }
            }
        };
        let (verdict, reason) = self.cfg.policy.decide(k.ln_k, k.flags, classification);
        (self.finish(d, verdict, reason, recv_ns), learn)
    }

    /// Updates the mixture and the population statistics with a decided event — off
    /// the critical path, after the decision was published.
    ///
    /// # Errors
    /// Only when the warm-up fit fails (then the warm-up restarts).
    pub fn learn(&mut self, l: Learn) -> Result<(), ServiceError> {
        match l.kind {
            LearnKind::Nothing => Ok(()),
            LearnKind::NoMixture => {
                self.add_to_class(0, &l, 1.0);
                Ok(())
            }
            LearnKind::Online => {
                if let Model::Online(g) = &mut self.model {
                    // The posteriors of `decide` are reused when the model has not
                    // changed since (no update, no adoption in between).
                    let current = l.post_at == Some((self.model_epoch, g.n_updates()));
                    update_online(g, self.cfg.mixture.model, &l, current.then_some(&l.post));
                }
                let w = if self.cfg.population.posterior_weighting {
                    l.posterior
                } else {
                    1.0
                };
                self.add_to_class(l.class, &l, w);
                self.refit.accepted += 1;
                self.refit.reservoir.push(l.res_event());
                self.poll_refit()?;
                self.maybe_refit()
            }
            LearnKind::Warmup => {
                self.refit.accepted += 1;
                self.refit.reservoir.push(l.res_event());
                let full = match &mut self.model {
                    Model::Warmup(buf) => {
                        buf.ev.push(l);
                        buf.ev.len() >= self.cfg.warmup.events
                    }
                    Model::Fitting { during, .. } => {
                        if during.ev.len() < during.ev.capacity() {
                            during.ev.push(l);
                        }
                        let wait = self.cfg.warmup.wait_after;
                        if wait > 0 && during.ev.len() >= wait {
                            // Asked for (`warmup.wait_after`): a flow-controlled replay
                            // on a machine too slow for the fit. Never by default: a
                            // paced feed loses the events that arrive while we wait.
                            return self.wait_background();
                        }
                        false
                    }
                    _ => false,
                };
                if full {
                    self.start_fit();
                }
                self.poll_background()
            }
        }
    }

    fn add_to_class(&mut self, class: usize, l: &Learn, w: f64) {
        add_point(
            &mut self.classes,
            class,
            l.area_um,
            l.deform_corrected,
            l.ln_k,
            w,
        );
    }

    /// The fit options of the warm-up and of the refit: those of `analyze`.
    fn fit_spec(&self) -> FitSpec {
        FitSpec::of(&self.cfg)
    }

    /// Starts a refit when one is due and none is running (see [`refit`]). No
    /// allocation in background mode: the snapshot buffer travels to the worker and
    /// back.
    fn maybe_refit(&mut self) -> Result<(), ServiceError> {
        let r = &mut self.refit;
        if !self.cfg.refit.enabled || r.next_at == 0 || r.accepted < r.next_at || r.spare.is_none()
        {
            return Ok(());
        }
        let Model::Online(g) = &self.model else {
            return Ok(());
        };
        let mut current = ModelArrays {
            k: g.n_components(),
            w: [0.0; MAX_COMPONENTS],
            mu: [0.0; MAX_COMPONENTS],
            sd: [0.0; MAX_COMPONENTS],
        };
        for j in 0..current.k {
            if let Some((w, m, s)) = g.component(j) {
                (current.w[j], current.mu[j], current.sd[j]) = (w, m, s);
            }
        }
        let mut snap = r.spare.take().expect("checked above");
        r.reservoir.copy_into(&mut snap.events);
        r.next_at = refit::next_refit(
            r.next_at.max(r.accepted),
            self.cfg.warmup.events as u64,
            self.cfg.refit.every,
        );
        let job = refit::Job {
            snap,
            current,
            at_accepted: r.accepted,
        };
        match &r.worker {
            Some(w) => match w.tx.try_send(job) {
                Ok(()) => Ok(()),
                // The worker is gone (it panicked): no more refits, say so once.
                Err(e) => {
                    r.spare = Some(e.into_inner().snap);
                    r.next_at = 0;
                    Err(ServiceError::Refit(
                        "the worker thread ended; refits are off for this run".into(),
                    ))
                }
            },
            None => {
                let spec = self.fit_spec();
                let out = refit::run_job(job, &spec);
                self.take_outcome(out)
            }
        }
    }

    /// Whether a fit runs on a thread of its own now: the background warm-up fit, or a
    /// refit. The serve loop then lets a busy-polling hot thread sleep between events
    /// (`EventSource::yield_while_idle`), so that the fit does not take its core.
    pub fn fit_running(&self) -> bool {
        matches!(self.model, Model::Fitting { .. })
            || (self.refit.worker.is_some() && self.refit.spare.is_none())
    }

    /// Takes a finished background refit, if any (called by `learn` and by the serve
    /// loop between batches).
    ///
    /// # Errors
    /// Only the adoption's (an invalid model from the refit).
    pub fn poll_refit(&mut self) -> Result<(), ServiceError> {
        let Some(w) = &self.refit.worker else {
            return Ok(());
        };
        match w.rx.try_recv() {
            Ok(out) => self.take_outcome(out),
            Err(_) => Ok(()),
        }
    }

    fn take_outcome(&mut self, out: refit::Outcome) -> Result<(), ServiceError> {
        self.refit.runs += 1;
        let result = match &out.result {
            // A refit whose likelihoods are not finite says nothing: no change.
            Ok(ev) if !ev.gain_nats.is_finite() => Ok(()),
            Ok(ev) => {
                self.refit.last_gain = Some(ev.gain_nats);
                if ev.propose {
                    self.adopt(ev, &out)
                } else {
                    self.reanchor(ev, &out)
                }
            }
            // A refit that could not fit (e.g. too few distinct events) changes nothing.
            Err(_) => Ok(()),
        };
        self.refit.spare = Some(out.snap);
        result
    }

    /// Adopts a refit's model between two events (see [`refit`], "Adoption").
    fn adopt(&mut self, ev: &refit::Evaluation, out: &refit::Outcome) -> Result<(), ServiceError> {
        let at_accepted = out.at_accepted;
        let Model::Online(g) = &mut self.model else {
            return Ok(());
        };
        let new = OnlineGmm::from_model(&ev.full, self.cfg.mixture.online)?;
        let mut info = ModelChangeInfo {
            at_event: self.counters.events_in,
            at_accepted,
            snapshot_events: ev.n.min(u32::MAX as usize) as u32,
            ll_gain_nats: ev.gain_nats,
            old_n: g.n_components() as u8,
            new_n: new.n_components() as u8,
            old_mean: [0.0; MAX_COMPONENTS],
            old_weight: [0.0; MAX_COMPONENTS],
            new_mean: [0.0; MAX_COMPONENTS],
            new_weight: [0.0; MAX_COMPONENTS],
        };
        for j in 0..g.n_components() {
            if let Some((w, m, _)) = g.component(j) {
                (info.old_weight[j], info.old_mean[j]) = (w, m);
            }
        }
        for j in 0..new.n_components() {
            if let Some((w, m, _)) = new.component(j) {
                (info.new_weight[j], info.new_mean[j]) = (w, m);
            }
        }
        **g = new;
        self.model_epoch += 1;
        self.rebuild_classes(out);
        self.refit.changes += 1;
        self.refit.last_change = Some(info);
        Ok(())
    }

    /// Re-anchors the online model at the local optimum of the current decomposition
    /// on the refit's snapshot (see [`refit`], "Re-anchoring"): same labels, no model
    /// change; the class statistics are rebuilt while the snapshot holds every event
    /// they summarise.
    fn reanchor(
        &mut self,
        ev: &refit::Evaluation,
        out: &refit::Outcome,
    ) -> Result<(), ServiceError> {
        let Model::Online(g) = &mut self.model else {
            return Ok(());
        };
        if ev.local.n_components() != g.n_components() {
            return Ok(());
        }
        **g = OnlineGmm::from_model(&ev.local, self.cfg.mixture.online)?;
        self.model_epoch += 1;
        self.refit.reanchors += 1;
        if out.at_accepted <= out.snap.events.len() as u64 {
            self.rebuild_classes(out);
        }
        Ok(())
    }

    /// Every class's running statistics rebuilt under the model just installed: the
    /// snapshot's events with the classes the worker gave them, then the events
    /// accepted since the snapshot (the reservoir's newest), classified here.
    fn rebuild_classes(&mut self, out: &refit::Outcome) {
        let kind = self.cfg.mixture.model;
        let Model::Online(g) = &self.model else {
            return;
        };
        let n = g.n_components();
        if n == self.classes.len() {
            for c in &mut self.classes {
                c.n = 0;
                c.line.reset();
                c.median.reset();
            }
        } else {
            self.reset_classes(n);
        }
        let Model::Online(g) = &self.model else {
            return;
        };
        let weighting = self.cfg.population.posterior_weighting;
        let since = (self.refit.accepted.saturating_sub(out.at_accepted) as usize)
            .min(self.refit.reservoir.len());
        let skip = self.refit.reservoir.len() - since;
        let mut post = NO_POST;
        let assigned = out.snap.events.iter().zip(out.snap.assign.iter().copied());
        let newer = self.refit.reservoir.iter().skip(skip).map(|e| {
            let f = &e.fit;
            (
                e,
                classify_online(g, kind, f.ln_k, f.censored, &f.obs, &mut post),
            )
        });
        for (e, (class, p)) in assigned.chain(newer) {
            add_point(
                &mut self.classes,
                class,
                e.area_um,
                e.deform_corrected,
                e.fit.ln_k,
                if weighting { p } else { 1.0 },
            );
        }
    }

    /// Model changes adopted so far (background refits that replaced the model).
    pub fn model_changes(&self) -> u64 {
        self.refit.changes
    }

    /// The last adopted model change.
    pub fn last_model_change(&self) -> Option<&ModelChangeInfo> {
        self.refit.last_change.as_ref()
    }

    /// Refits run so far, and the gain (nats) of the last one, adopted or not.
    pub fn refits(&self) -> (u64, Option<f64>) {
        (self.refit.runs, self.refit.last_gain)
    }

    /// Refits that re-anchored the online model in the same decomposition (no model
    /// change; [`refit`], "Re-anchoring").
    pub fn reanchors(&self) -> u64 {
        self.refit.reanchors
    }

    /// Whether a background refit is running now.
    pub fn refit_running(&self) -> bool {
        self.refit.spare.is_none()
    }

    /// Fits the warm-up model: on a thread of its own (`warmup.background`, the
    /// default, so the hot path never waits for EM), or right here.
    fn start_fit(&mut self) {
        let Model::Warmup(buf) = std::mem::replace(&mut self.model, Model::Disabled) else {
            return;
        };
        let events = buf.fit_events();
        // The same fit as `analyze` and the refit.
        let spec = self.fit_spec();
        let (tx, rx) = crossbeam_channel::bounded(1);
        let fit = move || {
            let _ = tx.send(
                fit_events(
                    spec.kind,
                    &events,
                    &spec.options(),
                    &DeconvOptions::default(),
                )
                .map(|f| f.model),
            );
        };
        if self.cfg.warmup.background {
            std::thread::Builder::new()
                .name("guvsort-warmup-fit".into())
                .spawn(fit)
                .expect("spawn the warm-up fit thread");
        } else {
            fit();
        }
        let n = self.cfg.warmup.events;
        self.model = Model::Fitting {
            fitted: buf,
            during: WarmupBuf::new(n.max(self.cfg.warmup.wait_after)),
            rx,
        };
    }

    /// Takes the warm-up model when its fit has finished. Called by `learn` and by the
    /// serve loop between batches.
    ///
    /// # Errors
    /// The warm-up fit failed (the warm-up then starts over).
    pub fn poll_background(&mut self) -> Result<(), ServiceError> {
        self.take_background(false)
    }

    /// Blocks until the warm-up fit has finished, then takes its model.
    fn wait_background(&mut self) -> Result<(), ServiceError> {
        self.take_background(true)
    }

    fn take_background(&mut self, block: bool) -> Result<(), ServiceError> {
        let lost =
            || mixture::MixtureError::InvalidModel("the warm-up fit thread ended without a result");
        let result = match &self.model {
            Model::Fitting { rx, .. } if block => rx.recv().unwrap_or_else(|_| Err(lost())),
            Model::Fitting { rx, .. } => match rx.try_recv() {
                Ok(r) => r,
                Err(crossbeam_channel::TryRecvError::Empty) => return Ok(()),
                Err(crossbeam_channel::TryRecvError::Disconnected) => Err(lost()),
            },
            _ => return Ok(()),
        };
        let Model::Fitting { fitted, during, .. } =
            std::mem::replace(&mut self.model, Model::Disabled)
        else {
            return Ok(());
        };
        let model = match result {
            Ok(m) => m,
            Err(e) => {
                self.model = Model::Warmup(WarmupBuf::new(self.cfg.warmup.events));
                return Err(e.into());
            }
        };
        let mut g = OnlineGmm::from_model(&model, self.cfg.mixture.online)?;
        let n = g.n_components();
        self.reset_classes(n);
        // Seed the populations with the warm-up events, hard-assigned by the fitted
        // model; the events decided while it was fitted also update the model.
        let kind = self.cfg.mixture.model;
        for (i, l) in fitted.ev.iter().chain(during.ev.iter()).enumerate() {
            let mut post = NO_POST;
            let (class, p) = classify_online(&g, kind, l.ln_k, l.censored, &l.obs, &mut post);
            if i >= fitted.ev.len() {
                update_online(&mut g, kind, l, Some(&post));
            }
            let w = if self.cfg.population.posterior_weighting {
                p
            } else {
                1.0
            };
            self.add_to_class(class, l, w);
        }
        self.model = Model::Online(Box::new(g));
        self.model_epoch += 1;
        self.refit.next_at = self.refit.accepted + self.cfg.warmup.events as u64;
        Ok(())
    }

    /// The running population report.
    pub fn report(&mut self) -> PopulationReport {
        let mut r = PopulationReport::new(self.current_measurement, self.reports, monotonic_ns());
        self.reports += 1;
        r.events_in = self.counters.events_in;
        r.decisions = self.counters.decisions;
        r.drops = self.counters.drops;
        r.model_changes = self.refit.changes;
        if let Some(c) = &self.refit.last_change {
            let n = MAX_CLASSES.min(MAX_COMPONENTS);
            let mut lc = guvsort_proto::ModelChange {
                at_event: c.at_event,
                snapshot_events: c.snapshot_events,
                old_n: c.old_n,
                new_n: c.new_n,
                ll_gain_nats: c.ll_gain_nats,
                ..Default::default()
            };
            lc.old_mean[..n].copy_from_slice(&c.old_mean[..n]);
            lc.old_weight[..n].copy_from_slice(&c.old_weight[..n]);
            lc.new_mean[..n].copy_from_slice(&c.new_mean[..n]);
            lc.new_weight[..n].copy_from_slice(&c.new_weight[..n]);
            r.last_change = lc;
        }
        let model = self.model();
        let km = self
            .measurements
            .iter()
            .find(|m| m.id == self.current_measurement);
        if let Some(km) = km {
            r.measurement_overridden = km.provenance.overridden;
            r.measurement_defaulted = km.provenance.defaulted;
        }
        let n = self.classes.len().min(MAX_CLASSES);
        r.n_classes = n as u8;
        for (i, c) in self.classes.iter().take(n).enumerate() {
            let mut s = ClassStats {
                flags: class_flags::VALID,
                n: c.n,
                ..ClassStats::default()
            };
            if let Some(g) = &model {
                s.weight = g.weights()[i];
                s.lnk_mean = g.means()[i];
                s.lnk_sd = g.sds()[i];
            } else {
                s.weight = 1.0;
            }
            match c.median.median() {
                Some(m) => s.k_direct_median = m.value.exp(),
                None => s.flags |= class_flags::NO_DIRECT_MEDIAN,
            }
            let ck = km.and_then(|km| {
                c.line.fit().and_then(|f| {
                    population::collective_k(
                        &f,
                        &self.cfg.laws.collective,
                        km.meas.channel_width_um,
                        km.ln_scale,
                        0.95,
                    )
                    .ok()
                })
            });
            match ck.as_ref().and_then(|ck| ck.k.map(|k| (k, ck))) {
                Some((k, ck)) => {
                    s.k_running = k;
                    match ck.ci_lo {
                        Some(lo) => s.k_ci_lo = lo,
                        None => s.flags |= class_flags::CI_LO_UNBOUNDED,
                    }
                    match ck.ci_hi {
                        Some(hi) => s.k_ci_hi = hi,
                        None => s.flags |= class_flags::CI_HI_UNBOUNDED,
                    }
                }
                None => {
                    s.flags |= class_flags::NO_K_RUNNING
                        | class_flags::CI_LO_UNBOUNDED
                        | class_flags::CI_HI_UNBOUNDED
                }
            }
            r.classes[i] = s;
        }
        r
    }
}

#[cfg(test)]
mod tests {
    //! Hostile events on the live path: each is rejected with its reason code and
    //! counted, the sorter keeps going, and nothing in a decision is NaN.
    use super::*;
    use guvsort_proto::{MediumCode, Verdict};

    /// A CellCarrierB measurement at 23.7 °C with a 250 × 80 px ROI.
    fn info(id: u32) -> MeasurementInfo {
        let mut m = MeasurementInfo::new(id, 0.34, 0.08, 20.0);
        m.medium = MediumCode::CellCarrierB.code();
        m.temperature_c = 23.7;
        m.roi_width = 250;
        m.roi_height = 80;
        m
    }

    /// A rasterised circle of radius `r` px centred at (cx, cy), in order.
    fn circle(cx: f64, cy: f64, r: f64) -> Vec<(u16, u16)> {
        let mut v: Vec<(u16, u16)> = Vec::new();
        for i in 0..360 {
            let t = (i as f64).to_radians();
            let p = (
                (cx + r * t.cos()).round() as u16,
                (cy + r * t.sin()).round() as u16,
            );
            if v.last() != Some(&p) && v.first() != Some(&p) {
                v.push(p);
            }
        }
        v
    }

    fn event(mid: u32, idx: u64, pts: &[(u16, u16)]) -> Box<ContourEvent> {
        let mut ev = Box::new(ContourEvent::new(mid, idx, 0, idx));
        ev.set_points(pts).expect("fits");
        ev
    }

    fn assert_finite(d: &SortDecision) {
        for v in [
            d.posterior as f64,
            d.deform_corrected as f64,
            d.ln_k,
            d.area_um as f64,
        ] {
            assert!(v.is_finite(), "non-finite number in {d:?}");
        }
    }

    /// `learn` reuses `decide`'s deconvolved posteriors only while the model they were
    /// computed under is current: a sorter that decides two events before learning
    /// either must end exactly where one that decides and learns each in turn does
    /// (the second token is stale after the first update and is recomputed).
    #[test]
    fn learn_reuses_posteriors_only_while_they_are_current() {
        let sim = crate::simulate::simulate(crate::simulate::Scene::Mixed, 400, 3);
        let mut cfg = SorterConfig::default();
        cfg.mixture.components = crate::mixture::Components::Fixed(3);
        cfg.warmup.events = 150;
        cfg.warmup.background = false;
        cfg.refit.enabled = false;
        cfg.policy.deadline_us = 0;
        let info = crate::wire::measurement_info(1, &sim.meta, "t");
        let (mut a, mut b) = (
            Sorter::new(cfg.clone(), None).unwrap(),
            Sorter::new(cfg, None).unwrap(),
        );
        a.on_measurement(&info, &Overrides::default()).unwrap();
        b.on_measurement(&info, &Overrides::default()).unwrap();
        let evs: Vec<Box<ContourEvent>> = sim
            .events
            .iter()
            .enumerate()
            .map(|(i, e)| {
                let mut ev = Box::new(ContourEvent::new(1, i as u64, 0, i as u64));
                crate::wire::fill_event(&mut ev, &e.contour);
                ev
            })
            .collect();
        for pair in evs.chunks(2) {
            // a: decide both, then learn both; b: one at a time.
            let la: Vec<Learn> = pair.iter().map(|e| a.decide(e, 0).1).collect();
            for l in la {
                a.learn(l).unwrap();
            }
            for e in pair {
                let (_, l) = b.decide(e, 0);
                b.learn(l).unwrap();
            }
        }
        let (ma, mb) = (a.model().expect("warmed up"), b.model().expect("warmed up"));
        assert_eq!(ma, mb, "interleaved learning changed the online model");
        assert_eq!(ma.n_components(), 3);
        let (ra, rb) = (a.report(), b.report());
        assert_eq!(ra.classes, rb.classes);
    }

    #[test]
    fn hostile_events_are_rejected_with_their_reason_and_counted() {
        let mut s = Sorter::new(SorterConfig::default(), None).unwrap();
        s.on_measurement(&info(1), &Overrides::default()).unwrap();
        let good = circle(120.0, 40.0, 20.0);
        let mut expect: Vec<(&str, ReasonCode)> = Vec::new();
        let mut run =
            |s: &mut Sorter, what: &'static str, ev: &ContourEvent, want: Option<ReasonCode>| {
                let (d, l) = s.decide(ev, 0);
                assert_finite(&d);
                if let Some(r) = want {
                    assert_eq!(d.reason, r.code(), "{what}: {d:?}");
                    assert_eq!(d.verdict, Verdict::Reject.code(), "{what}");
                    expect.push((what, r));
                } else {
                    assert_ne!(d.verdict, Verdict::Reject.code(), "{what}: {d:?}");
                }
                s.learn(l).unwrap();
            };
        run(&mut s, "a good vesicle", &event(1, 0, &good), None);
        let mut wrong_version = event(1, 1, &good);
        wrong_version.version = PROTO_VERSION + 1;
        run(
            &mut s,
            "wrong proto version",
            &wrong_version,
            Some(ReasonCode::REJECT_VERSION),
        );
        run(
            &mut s,
            "unknown measurement id",
            &event(7, 2, &good),
            Some(ReasonCode::UNKNOWN_MEASUREMENT),
        );
        let mut too_many = event(1, 3, &good);
        too_many.n_points = MAX_POINTS as u32 + 1;
        run(
            &mut s,
            "point count beyond capacity",
            &too_many,
            Some(ReasonCode::REJECT_TOO_MANY_POINTS),
        );
        let mut outside = good.clone();
        outside[5] = (300, 40);
        run(
            &mut s,
            "x outside the 250 px ROI",
            &event(1, 4, &outside),
            Some(ReasonCode::REJECT_CONTOUR),
        );
        let mut below = good.clone();
        below[9] = (120, 80);
        run(
            &mut s,
            "y = ROI height",
            &event(1, 5, &below),
            Some(ReasonCode::REJECT_CONTOUR),
        );
        run(
            &mut s,
            "collinear points",
            &event(1, 6, &[(10, 10), (11, 11), (12, 12), (13, 13)]),
            Some(ReasonCode::REJECT_CONTOUR),
        );
        run(
            &mut s,
            "no points",
            &event(1, 7, &[]),
            Some(ReasonCode::REJECT_CONTOUR),
        );
        run(
            &mut s,
            "the next good vesicle",
            &event(1, 8, &circle(100.0, 40.0, 21.0)),
            None,
        );
        run(
            &mut s,
            "a duplicated index",
            &event(1, 8, &good),
            Some(ReasonCode::DUPLICATE_INDEX),
        );
        run(
            &mut s,
            "an index out of order",
            &event(1, 3, &good),
            Some(ReasonCode::DUPLICATE_INDEX),
        );
        run(&mut s, "the sorter keeps going", &event(1, 9, &good), None);

        let c = s.counters();
        assert_eq!(c.events_in, 12);
        assert_eq!(
            c.decided() + c.dropped(),
            c.events_in,
            "events in = decisions + drops"
        );
        for r in [
            ReasonCode::REJECT_VERSION,
            ReasonCode::UNKNOWN_MEASUREMENT,
            ReasonCode::REJECT_TOO_MANY_POINTS,
            ReasonCode::REJECT_CONTOUR,
            ReasonCode::DUPLICATE_INDEX,
        ] {
            let n = expect.iter().filter(|(_, e)| *e == r).count() as u64;
            assert_eq!(c.decisions[r.code() as usize], n, "count of {r:?}");
        }
        // The report carries the same counts and no NaN.
        let rep = s.report();
        assert_eq!(rep.events_in, 12);
        assert_eq!(
            rep.decisions[ReasonCode::DUPLICATE_INDEX.code() as usize],
            2
        );
    }

    /// The deadline counts from the acquisition timestamp (CLOCK_MONOTONIC, same host):
    /// an event stamped 5 ms ago is late for a 1 ms deadline however fast the sorter is;
    /// a fresh one is not. With `acquisition_clock = "foreign"` only receipt counts.
    #[test]
    fn events_stamped_in_the_past_miss_the_deadline_fresh_ones_do_not() {
        let mut cfg = SorterConfig::default();
        cfg.stages.mixture = false;
        cfg.policy.target = crate::policy::Target::KRange {
            k_min: 1e-3,
            k_max: 1e3,
        };
        // A 1 s deadline and events 5 s old: the outcome does not depend on how long a
        // decision takes on a loaded machine (a 1 ms deadline did, in a debug build).
        cfg.policy.deadline_us = 1_000_000;
        const OLD_NS: u64 = 5_000_000_000;
        let good = circle(120.0, 40.0, 20.0);
        let decide_stamped = |cfg: &SorterConfig, age_ns: u64| {
            let mut s = Sorter::new(cfg.clone(), None).unwrap();
            s.on_measurement(&info(1), &Overrides::default()).unwrap();
            let mut ev = event(1, 0, &good);
            let now = monotonic_ns();
            ev.timestamp_ns = now.saturating_sub(age_ns).max(1);
            let (d, _) = s.decide(&ev, now);
            (
                ReasonCode::from_u16(d.reason).unwrap(),
                Verdict::from_repr(d.verdict).unwrap(),
            )
        };
        let (late, verdict) = decide_stamped(&cfg, OLD_NS);
        assert_eq!(
            (late, verdict),
            (ReasonCode::DEADLINE, Verdict::NoSort),
            "5 s old at receipt, 1 s deadline"
        );
        // Fresh: stamped now (a vesicle decided within the deadline is not late).
        let (fresh, _) = decide_stamped(&cfg, 0);
        assert_ne!(fresh, ReasonCode::DEADLINE);
        // A foreign clock: the stamp says nothing, receipt counts.
        cfg.transport.acquisition_clock = AcquisitionClock::Foreign;
        let (foreign, _) = decide_stamped(&cfg, OLD_NS);
        assert_ne!(foreign, ReasonCode::DEADLINE);
        // Not stamped (0): receipt counts, not the host's uptime.
        cfg.transport.acquisition_clock = AcquisitionClock::Monotonic;
        let mut s = Sorter::new(cfg.clone(), None).unwrap();
        s.on_measurement(&info(1), &Overrides::default()).unwrap();
        let (d, _) = s.decide(&event(1, 0, &good), monotonic_ns());
        assert_ne!(d.reason, ReasonCode::DEADLINE.code());
    }

    /// `fit_running` (what lets the serve loop's busy poll sleep) is true from the start
    /// of the background warm-up fit until its model is taken, and again while a
    /// background refit's job is out; false before, between and with the fits in line.
    #[test]
    fn fit_running_while_a_fit_is_on_its_thread() {
        use crate::simulate::{simulate, Scene};
        let sim = simulate(Scene::Dopc, 700, 4);
        let info = crate::wire::measurement_info(1, &sim.meta, "t");
        let events: Vec<Box<ContourEvent>> = sim
            .events
            .iter()
            .enumerate()
            .map(|(i, e)| {
                let mut ev = Box::new(ContourEvent::new(1, i as u64, 0, 0));
                crate::wire::fill_event(&mut ev, &e.contour);
                ev
            })
            .collect();
        let run = |background: bool| {
            let mut cfg = SorterConfig::default();
            cfg.warmup.events = 150;
            cfg.warmup.background = background;
            cfg.refit.background = background;
            cfg.policy.deadline_us = 0;
            let mut s = Sorter::new(cfg, None).unwrap();
            s.on_measurement(&info, &Overrides::default()).unwrap();
            let (mut warmup_seen, mut refit_seen) = (false, false);
            for ev in &events {
                let (_, l) = s.decide(ev, monotonic_ns());
                s.learn(l).unwrap();
                let running = s.fit_running();
                warmup_seen |= running && matches!(s.model, Model::Fitting { .. });
                refit_seen |= running && s.refit.spare.is_none();
                // Wait for each fit, so that the next one is scheduled in this stream.
                let t = std::time::Instant::now();
                while s.fit_running() && t.elapsed() < std::time::Duration::from_secs(60) {
                    std::thread::sleep(std::time::Duration::from_millis(1));
                    s.poll_background().unwrap();
                    s.poll_refit().unwrap();
                }
                assert!(!s.fit_running(), "a fit did not finish in 60 s");
            }
            assert!(matches!(s.model, Model::Online(_)));
            assert!(s.refit.runs >= 1, "no refit ran");
            (warmup_seen, refit_seen)
        };
        assert_eq!(run(true), (true, true));
        assert_eq!(run(false), (false, false));
    }

    /// `[measurement]`: defaults fill only what the acquisition leaves unknown, overrides
    /// replace and are announced; a refusal names the field and the config key.
    #[test]
    fn measurement_defaults_fill_unknowns_overrides_replace_and_both_are_announced() {
        use guvsort_proto::{measurement_fields as mf, MeasurementField, MeasurementState};
        let mut no_temp = info(3);
        no_temp.temperature_c = f64::NAN;
        // No rules: refused, naming temperature_c and the key that would fix it.
        let mut s = Sorter::new(SorterConfig::default(), None).unwrap();
        let (st, m) = s.announce(&no_temp);
        assert!(m.is_none());
        assert_eq!(
            (st.state(), st.field()),
            (
                Some(MeasurementState::REJECTED),
                Some(MeasurementField::TEMPERATURE_C)
            )
        );
        assert!(
            st.message().contains("measurement.defaults.temperature_c"),
            "{}",
            st.message()
        );
        assert!(
            !st.message().contains("--temperature"),
            "serve has no such flag: {}",
            st.message()
        );
        let (d, _) = s.decide(&event(3, 0, &circle(120.0, 40.0, 20.0)), 0);
        assert_eq!(d.reason, ReasonCode::UNKNOWN_MEASUREMENT.code());

        // A default temperature fills the NaN, and says so.
        let mut cfg = SorterConfig::default();
        cfg.measurement.defaults.temperature_c = Some(22.0);
        let mut s = Sorter::new(cfg.clone(), None).unwrap();
        let (st, m) = s.announce(&no_temp);
        let m = m.expect("accepted with the default");
        assert_eq!(
            (st.state(), st.defaulted, st.overridden),
            (Some(MeasurementState::ACCEPTED), mf::TEMPERATURE_C, 0)
        );
        assert_eq!(m.temperature_c, Some(22.0));
        // … but not an announced temperature: 23.7 °C stays 23.7 °C (η 4.713 mPa·s at 0.08 µL/s).
        let (st, m) = s.announce(&info(4));
        assert_eq!((st.defaulted, m.unwrap().temperature_c), (0, Some(23.7)));
        assert!(
            (st.viscosity_mpa_s - 4.713).abs() < 5e-4,
            "{}",
            st.viscosity_mpa_s
        );

        // An override replaces the announced value and is announced in status and report.
        cfg.measurement.overrides.temperature_c = Some(22.0);
        let mut s = Sorter::new(cfg, None).unwrap();
        let (st, m) = s.announce(&info(5));
        assert_eq!((st.overridden, st.defaulted), (mf::TEMPERATURE_C, 0));
        assert_eq!(m.unwrap().temperature_c, Some(22.0));
        assert!(
            st.message()
                .contains("measurement.overrides: temperature_c"),
            "{}",
            st.message()
        );
        assert!(
            (st.viscosity_mpa_s - 4.713).abs() > 0.05,
            "the override changed η: {}",
            st.viscosity_mpa_s
        );
        assert_eq!(s.report().measurement_overridden, mf::TEMPERATURE_C);

        // A wrong version is a rejected status too, not silence.
        let mut v = info(6);
        v.version = 1;
        let (st, _) = s.announce(&v);
        assert_eq!(st.field(), Some(MeasurementField::VERSION));
    }

    #[test]
    fn broken_metadata_is_refused_naming_the_field_and_its_events_stay_unknown() {
        let mut s = Sorter::new(SorterConfig::default(), None).unwrap();
        type Breaker = fn(&mut MeasurementInfo);
        let cases: [(&str, Breaker); 8] = [
            ("temperature", |m| m.temperature_c = 240.0),
            ("temperature", |m| m.temperature_c = -5.0),
            ("pixel", |m| m.pixel_size_um = f64::NAN),
            ("pixel", |m| m.pixel_size_um = 0.0),
            ("pixel", |m| m.pixel_size_um = -0.34),
            ("flow", |m| m.flow_rate_ul_s = -0.08),
            ("channel", |m| m.channel_width_um = 0.0),
            ("flow", |m| m.flow_rate_ul_s = f64::INFINITY),
        ];
        for (i, (field, broken)) in cases.iter().enumerate() {
            let id = 10 + i as u32;
            let mut m = info(id);
            broken(&mut m);
            let e = s
                .on_measurement(&m, &Overrides::default())
                .expect_err("refused");
            assert!(
                e.to_string().to_lowercase().contains(field),
                "case {i}: {e}"
            );
            let (d, _) = s.decide(&event(id, 0, &circle(120.0, 40.0, 20.0)), 0);
            assert_eq!(d.reason, ReasonCode::UNKNOWN_MEASUREMENT.code(), "case {i}");
            assert_finite(&d);
        }
        let mut v = info(20);
        v.version = PROTO_VERSION + 1;
        assert!(matches!(
            s.on_measurement(&v, &Overrides::default()),
            Err(ServiceError::Version { .. })
        ));
        assert_eq!(s.counters().decided(), cases.len() as u64);
    }
}
