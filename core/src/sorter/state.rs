//! The sorter's persisted state (`serve --state PATH`, `[state]`): what a restarted
//! `serve` needs to continue where the killed one stopped, without a new warm-up.
//!
//! [`Sorter::snapshot`] copies the learned state into a [`SorterState`] (cheap: a few
//! kB plus the non-empty histogram bins; it allocates, so the serve loop calls it
//! between batches, never per event); `guvsort_io::state::write` stores it as JSON atomically (a temp
//! file in the same directory, fsync, rename, fsync of the directory: a SIGKILL at any
//! moment leaves either the old file or the new one, never a torn one); `guvsort_io::state::read` and
//! [`Sorter::restore`] bring it back. After a restore the sorter decides every event
//! exactly as the original would have (same posteriors, ln K, running K, bit for bit;
//! `serde_json` is built with `float_roundtrip`), test
//! `snapshot_json_restore_gives_identical_decisions`.
//!
//! # Format (`"format": "guvsort-sorter-state"`, `"version": 2`)
//! One JSON object; every number finite (JSON has no NaN: a `null`, `NaN` or a number
//! out of range where a number belongs is refused with the file and the field path).
//!
//! | field | meaning |
//! |---|---|
//! | `format`, `version` | `"guvsort-sorter-state"`, `2`; anything else is refused (a version-1 file, from before the refit, is refused too: delete it to warm up afresh) |
//! | `instrument` | the scene's `instrument`; must equal the config's |
//! | `status` | `"warmup"` (still collecting warm-up events), `"online"` (the online mixture decides), `"no_mixture"` (`stages.mixture = false`) |
//! | `mixture` | `null` unless `online`: the [`OnlineState`] — `params` (the `[mixture.online]` the statistics were learned with; must equal the config's), `n_updates`, `skipped`, and per label `components[j]`: `label` (= j), `weight`, `mean`, `sd` (effective ln K parameters, derived: a restore recomputes and checks them), `prior_weight`, `prior_mean`, `prior_sd` (the warm-up model), `s0`, `m`, `v` (the statistics of [`crate::mixture::online`]), `starved_for`, `reseeds` |
//! | `warmup_events` | while `warmup`: the accepted events buffered for the warm-up fit, each `ln_k`, `area_um`, `deform_corrected`, `censored`, `obs` (the deconvolved model's observation: `d`, `b`, `c`, `sd_d`, [`crate::mixture::DeformObs`]); empty otherwise |
//! | `refit` | the background refit ([`super::refit`]): `accepted` (events that reached the mixture), `next_at` (accepted count of the next refit, 0 none), `runs`, `changes` (model changes adopted: a restored sorter keeps the count), `reanchors` (refits that re-anchored the online model in the same decomposition; absent = 0), `last_change` (`null` or the [`super::refit::ModelChangeInfo`]: `at_event`, `at_accepted`, `snapshot_events`, `ll_gain_nats`, `old_n`, `new_n`, `old_mean`, `old_weight`, `new_mean`, `new_weight`), `last_gain` (nats of the last refit, or `null`), `reservoir` (its events oldest first, as `warmup_events`) |
//! | `classes[j]` | per class (label j): `label`, `n` (events learned into it), `line` (the running D(A) fit that gives the collective K: `phi`, `weight_sum`, `mean_a`, `mean_d`, `s_aa`, `s_ad`, `s_dd`, `n`, `first_a`, `all_a_equal`, `rejected`; `phi` must equal `population.forgetting`), `ln_k_histogram` (the running direct-law median: `lo`, `width`, `bins`, `under`, `over`, `n`, `rejected`, `counts` = `[bin, count]` of the non-empty bins) |
//! | `counters` | cumulative `events_in`, `decisions` and `drops` by reason name (`"SORT"`, `"QUEUE_FULL"`, …; zero counts omitted), `verdicts` by name (`"Sort"`, `"NoSort"`, `"Reject"`); `events_in` = Σ decisions + Σ drops |
//! | `reports` | population reports emitted so far (the next report's `report_index`) |
//!
//! A restore checks, and refuses with the field named: the component count against
//! `mixture.components` (`{ fixed = k }`: exactly k; `{ auto = { max } }`: 1..=max),
//! labels 0..k in order in `mixture.components` and in `classes`, one class per
//! component (one class while warming up or without a mixture), the status against
//! `stages.mixture`, `mixture.params` and `line.phi` against the config, every count
//! consistent (`classes[j].n` = `line.n + line.rejected` = `ln_k_histogram.n +
//! ln_k_histogram.rejected`; the counters' sums).
//!
//! # Not persisted
//! - The measurements and their last event index (the duplicate check starts afresh):
//!   the acquisition re-announces the current measurement (iceoryx2 keeps it with
//!   history 1, so a restarted sorter gets it with the next event).
//! - Events decided after the last persist and before a kill: they are missing from
//!   the counters and from the learned state (persist more often to lose fewer).
//! - The transport's loss accounting, the latency histogram of the dashboard, the
//!   recorder's state (it has its own crash recovery).
//! - A warm-up fit that was running: the buffered events are kept and the fit is
//!   redone at restore (events that came during it are learned online after it).

use super::refit::{ModelChangeInfo, ResEvent, Reservoir};
use super::{ClassPop, Counters, Learn, LearnKind, Model, Sorter, WarmupBuf, NOTHING};
use crate::mixture::DeformObs;
use crate::mixture::{Components, OnlineGmm, OnlineParams, OnlineState, MAX_COMPONENTS};
use crate::population::{HistogramMedian, HistogramState, RunningLineFit, RunningLineState};
use guvsort_proto::{DropReason, ReasonCode, Verdict};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// `format` of a state file.
pub const STATE_FORMAT: &str = "guvsort-sorter-state";
/// `version` of the state-file format this build reads and writes.
pub const STATE_VERSION: u32 = 2;

/// Where the sorter stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Status {
    Warmup,
    Online,
    NoMixture,
}

/// One buffered warm-up event.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WarmupEvent {
    pub ln_k: f64,
    pub area_um: f64,
    pub deform_corrected: f64,
    pub censored: bool,
    pub obs: DeformObs,
}

impl WarmupEvent {
    fn of(l: &Learn) -> WarmupEvent {
        WarmupEvent {
            ln_k: l.ln_k,
            area_um: l.area_um,
            deform_corrected: l.deform_corrected,
            censored: l.censored,
            obs: l.obs,
        }
    }
    fn of_res(e: &ResEvent) -> WarmupEvent {
        WarmupEvent {
            ln_k: e.fit.ln_k,
            area_um: e.area_um,
            deform_corrected: e.deform_corrected,
            censored: e.fit.censored,
            obs: e.fit.obs,
        }
    }
    fn learn(&self) -> Learn {
        Learn {
            kind: LearnKind::Warmup,
            ln_k: self.ln_k,
            area_um: self.area_um,
            deform_corrected: self.deform_corrected,
            censored: self.censored,
            obs: self.obs,
            ..NOTHING
        }
    }
    fn check(&self, at: &str) -> Result<(), StateInvalid> {
        finite(|| format!("{at}.ln_k"), self.ln_k)?;
        finite(|| format!("{at}.area_um"), self.area_um)?;
        finite(|| format!("{at}.deform_corrected"), self.deform_corrected)?;
        finite(|| format!("{at}.obs.d"), self.obs.d)?;
        finite(|| format!("{at}.obs.c"), self.obs.c)?;
        if !(self.obs.b.is_finite() && self.obs.b > 0.0) {
            return Err(bad(
                format!("{at}.obs.b"),
                format!("{} must be finite and > 0", self.obs.b),
            ));
        }
        if !(self.obs.sd_d.is_finite() && self.obs.sd_d > 0.0) {
            return Err(bad(
                format!("{at}.obs.sd_d"),
                format!("{} must be finite and > 0", self.obs.sd_d),
            ));
        }
        Ok(())
    }
}

/// The background refit's persisted state (module docs, `refit`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RefitPersist {
    pub accepted: u64,
    pub next_at: u64,
    pub runs: u64,
    pub changes: u64,
    /// Re-anchors of the online model (refits in the same decomposition).
    #[serde(default)]
    pub reanchors: u64,
    pub last_change: Option<ModelChangeInfo>,
    pub last_gain: Option<f64>,
    pub reservoir: Vec<WarmupEvent>,
}

/// One class's running statistics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClassState {
    pub label: usize,
    pub n: u64,
    pub line: RunningLineState,
    pub ln_k_histogram: HistogramState,
}

/// The cumulative counters, by name.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CounterState {
    pub events_in: u64,
    pub decisions: BTreeMap<String, u64>,
    pub drops: BTreeMap<String, u64>,
    pub verdicts: BTreeMap<String, u64>,
}

/// The persisted state of a [`Sorter`]; see the module docs, field by field.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SorterState {
    pub format: String,
    pub version: u32,
    pub instrument: String,
    pub status: Status,
    pub mixture: Option<OnlineState>,
    pub warmup_events: Vec<WarmupEvent>,
    pub refit: RefitPersist,
    pub classes: Vec<ClassState>,
    pub counters: CounterState,
    pub reports: u64,
}

/// A state that is inconsistent in itself or with the configuration: the field (a
/// path into the JSON, or a config key) and why.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {why}")]
pub struct StateInvalid {
    pub field: String,
    pub why: String,
}

fn bad(field: impl Into<String>, why: impl Into<String>) -> StateInvalid {
    StateInvalid {
        field: field.into(),
        why: why.into(),
    }
}

/// A state file's text is not a valid state ([`SorterState::from_json`]); each
/// variant names what is at fault.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum StateParseError {
    /// `format` is missing or not [`STATE_FORMAT`]: another kind of file.
    #[error("format: {found}, expected {STATE_FORMAT:?} (not a guvsort sorter state)")]
    Format {
        /// The value found (`missing` when absent).
        found: String,
    },
    /// `version` is missing or not [`STATE_VERSION`].
    #[error("version: {found}, this build reads version {STATE_VERSION}")]
    Version {
        /// The value found (`missing` when absent).
        found: String,
    },
    /// Not JSON, or a field missing, unknown, null or of the wrong type.
    #[error("{}{path}: {message}{}", if *not_json { "not valid JSON at " } else { "" }, if message.contains("null") { " (a non-finite number? a state file holds only finite numbers)" } else { "" })]
    Field {
        /// The field's path (`populations[0].mean`), `.` for the whole text.
        path: String,
        /// What serde said of it.
        message: String,
        /// The text is not JSON at all.
        not_json: bool,
    },
    /// Well-formed, but fails [`SorterState::validate`].
    #[error(transparent)]
    Invalid(#[from] StateInvalid),
}

fn finite(field: impl FnOnce() -> String, v: f64) -> Result<(), StateInvalid> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(bad(field(), format!("{v} is not a finite number")))
    }
}

/// Counts by code name, zero counts left out.
fn by_name<T: Copy>(
    counts: &[u64],
    all: &[T],
    code: impl Fn(T) -> usize,
    name: impl Fn(T) -> &'static str,
) -> BTreeMap<String, u64> {
    all.iter()
        .filter(|c| counts.get(code(**c)).is_some_and(|n| *n > 0))
        .map(|c| (name(*c).to_string(), counts[code(*c)]))
        .collect()
}

fn from_names<T: Copy>(
    field: &str,
    m: &BTreeMap<String, u64>,
    out: &mut [u64],
    lookup: impl Fn(&str) -> Option<T>,
    code: impl Fn(T) -> usize,
) -> Result<(), StateInvalid> {
    for (k, v) in m {
        let c =
            lookup(k).ok_or_else(|| bad(format!("{field}.{k}"), "not a code this build knows"))?;
        let slot = out
            .get_mut(code(c))
            .ok_or_else(|| bad(format!("{field}.{k}"), "code out of range"))?;
        *slot = *v;
    }
    Ok(())
}

impl CounterState {
    fn of(c: &Counters) -> CounterState {
        CounterState {
            events_in: c.events_in,
            decisions: by_name(
                &c.decisions,
                ReasonCode::ALL,
                |r| r.code() as usize,
                ReasonCode::name,
            ),
            drops: by_name(
                &c.drops,
                DropReason::ALL,
                |r| r.code() as usize,
                DropReason::name,
            ),
            verdicts: by_name(
                &c.verdicts,
                Verdict::ALL,
                |r| r.code() as usize,
                Verdict::name,
            ),
        }
    }

    fn counters(&self) -> Result<Counters, StateInvalid> {
        let mut c = Counters {
            events_in: self.events_in,
            ..Counters::default()
        };
        from_names(
            "counters.decisions",
            &self.decisions,
            &mut c.decisions,
            ReasonCode::from_name,
            |r| r.code() as usize,
        )?;
        from_names(
            "counters.drops",
            &self.drops,
            &mut c.drops,
            DropReason::from_name,
            |r| r.code() as usize,
        )?;
        from_names(
            "counters.verdicts",
            &self.verdicts,
            &mut c.verdicts,
            Verdict::from_name,
            |r| r.code() as usize,
        )?;
        let (d, x) = (
            c.decisions.iter().try_fold(0u64, |a, b| a.checked_add(*b)),
            c.drops.iter().try_fold(0u64, |a, b| a.checked_add(*b)),
        );
        if d.zip(x).and_then(|(d, x)| d.checked_add(x)) != Some(c.events_in) {
            return Err(bad(
                "counters.events_in",
                format!(
                    "{} is not the sum of the decisions and the drops",
                    c.events_in
                ),
            ));
        }
        if c.verdicts.iter().try_fold(0u64, |a, b| a.checked_add(*b)) != d {
            return Err(bad("counters.verdicts", "do not sum to the decisions"));
        }
        Ok(c)
    }
}

/// The classes' statistics as the sorter keeps them, checked.
fn class_pops(classes: &[ClassState]) -> Result<Vec<ClassPop>, StateInvalid> {
    classes
        .iter()
        .enumerate()
        .map(|(j, c)| {
            if c.label != j {
                return Err(bad(
                    format!("classes[{j}].label"),
                    format!(
                        "{} where label {j} belongs (labels are 0, 1, … in order)",
                        c.label
                    ),
                ));
            }
            let line = RunningLineFit::from_state(&c.line)
                .map_err(|e| bad(format!("classes[{j}].line"), e.to_string()))?;
            let mut median = HistogramMedian::for_ln_k();
            median
                .load_state(&c.ln_k_histogram)
                .map_err(|e| bad(format!("classes[{j}].ln_k_histogram"), e.to_string()))?;
            if c.line.n.checked_add(c.line.rejected) != Some(c.n) {
                return Err(bad(
                    format!("classes[{j}].n"),
                    format!(
                        "{} is not line.n + line.rejected = {} + {}",
                        c.n, c.line.n, c.line.rejected
                    ),
                ));
            }
            if c.ln_k_histogram.n.checked_add(c.ln_k_histogram.rejected) != Some(c.n) {
                return Err(bad(
                    format!("classes[{j}].n"),
                    format!(
                        "{} is not ln_k_histogram.n + ln_k_histogram.rejected = {} + {}",
                        c.n, c.ln_k_histogram.n, c.ln_k_histogram.rejected
                    ),
                ));
            }
            Ok(ClassPop {
                n: c.n,
                line,
                median,
            })
        })
        .collect()
}

/// Relative agreement of a written derived value with the recomputed one.
fn agrees(written: f64, computed: f64) -> bool {
    (written - computed).abs() <= 1e-9 * computed.abs().max(1e-300) || written == computed
}

fn online_model(s: &OnlineState) -> Result<OnlineGmm, StateInvalid> {
    let k = s.components.len();
    if k == 0 || k > MAX_COMPONENTS {
        return Err(bad(
            "mixture.components",
            format!("{k} components; 1 to {MAX_COMPONENTS} are possible"),
        ));
    }
    s.params
        .validate()
        .map_err(|e| bad("mixture.params", e.to_string()))?;
    let mut sum_s0 = 0.0;
    for (j, c) in s.components.iter().enumerate() {
        let f = |name: &str| format!("mixture.components[{j}].{name}");
        if c.label != j {
            return Err(bad(
                f("label"),
                format!(
                    "{} where label {j} belongs (labels are 0, 1, … in order)",
                    c.label
                ),
            ));
        }
        for (name, v) in [
            ("weight", c.weight),
            ("mean", c.mean),
            ("sd", c.sd),
            ("prior_weight", c.prior_weight),
            ("prior_mean", c.prior_mean),
            ("prior_sd", c.prior_sd),
            ("s0", c.s0),
            ("m", c.m),
            ("v", c.v),
        ] {
            finite(|| f(name), v)?;
        }
        for (name, v) in [("prior_weight", c.prior_weight), ("prior_sd", c.prior_sd)] {
            if v <= 0.0 {
                return Err(bad(f(name), format!("{v} must be > 0")));
            }
        }
        if !(0.0..=1.0).contains(&c.s0) {
            return Err(bad(f("s0"), format!("{} must be in [0, 1]", c.s0)));
        }
        if c.v < 0.0 {
            return Err(bad(f("v"), format!("{} must be ≥ 0", c.v)));
        }
        sum_s0 += c.s0;
    }
    if (sum_s0 - 1.0).abs() > 1e-6 {
        return Err(bad(
            "mixture.components[*].s0",
            format!("sum to {sum_s0}, not 1"),
        ));
    }
    let g = OnlineGmm::from_state(s).map_err(|e| bad("mixture", e.to_string()))?;
    for (j, c) in s.components.iter().enumerate() {
        let (w, mu, sd) = g.component(j).expect("j < k");
        for (name, written, computed) in [
            ("weight", c.weight, w),
            ("mean", c.mean, mu),
            ("sd", c.sd, sd),
        ] {
            if !agrees(written, computed) {
                return Err(bad(format!("mixture.components[{j}].{name}"), format!("{written}, but the statistics and the prior give {computed} (edit s0, m, v or the prior, not the derived values)")));
            }
        }
    }
    Ok(g)
}

/// The first parameter in which two `[mixture.online]` differ, by key.
fn params_differ(a: &OnlineParams, b: &OnlineParams) -> Option<(String, String, String)> {
    let (va, vb) = (serde_json::to_value(a).ok()?, serde_json::to_value(b).ok()?);
    let (oa, ob) = (va.as_object()?, vb.as_object()?);
    oa.iter()
        .find(|(k, v)| ob.get(*k) != Some(*v))
        .map(|(k, v)| {
            (
                k.clone(),
                v.to_string(),
                ob.get(k).map_or_else(|| "?".into(), |x| x.to_string()),
            )
        })
}

impl SorterState {
    /// Checks the state in itself (not against a configuration): format, version,
    /// every number finite, ranges, labels, counts. `guvsort_io::state::write` refuses to
    /// write a state that fails, `read` refuses to return one.
    ///
    /// # Errors
    /// The first problem found, with its field path.
    pub fn validate(&self) -> Result<(), StateInvalid> {
        if self.format != STATE_FORMAT {
            return Err(bad(
                "format",
                format!("{:?}, expected {STATE_FORMAT:?}", self.format),
            ));
        }
        if self.version != STATE_VERSION {
            return Err(bad(
                "version",
                format!("{}, this build reads version {STATE_VERSION}", self.version),
            ));
        }
        match (self.status, &self.mixture) {
            (Status::Online, None) => return Err(bad("mixture", "null, but status is \"online\"")),
            (Status::Warmup | Status::NoMixture, Some(_)) => {
                return Err(bad(
                    "mixture",
                    format!("present, but status is {:?}", self.status),
                ))
            }
            _ => {}
        }
        if self.status != Status::Warmup && !self.warmup_events.is_empty() {
            return Err(bad(
                "warmup_events",
                format!(
                    "{} events, but status is {:?}",
                    self.warmup_events.len(),
                    self.status
                ),
            ));
        }
        for (i, e) in self.warmup_events.iter().enumerate() {
            e.check(&format!("warmup_events[{i}]"))?;
        }
        for (i, e) in self.refit.reservoir.iter().enumerate() {
            e.check(&format!("refit.reservoir[{i}]"))?;
        }
        if let Some(g) = self.refit.last_gain {
            finite(|| "refit.last_gain".to_string(), g)?;
        }
        if let Some(c) = &self.refit.last_change {
            finite(
                || "refit.last_change.ll_gain_nats".to_string(),
                c.ll_gain_nats,
            )?;
            for (name, v) in [
                ("old_mean", &c.old_mean),
                ("old_weight", &c.old_weight),
                ("new_mean", &c.new_mean),
                ("new_weight", &c.new_weight),
            ] {
                for (j, x) in v.iter().enumerate() {
                    finite(|| format!("refit.last_change.{name}[{j}]"), *x)?;
                }
            }
        }
        if self.refit.changes > self.refit.runs {
            return Err(bad(
                "refit.changes",
                format!(
                    "{} changes but {} refits run",
                    self.refit.changes, self.refit.runs
                ),
            ));
        }
        let k = match &self.mixture {
            Some(m) => online_model(m)?.n_components(),
            None => 1,
        };
        if self.classes.len() != k {
            return Err(bad(
                "classes",
                format!(
                    "{} classes, but {} expected ({})",
                    self.classes.len(),
                    k,
                    if self.mixture.is_some() {
                        "one per mixture component"
                    } else {
                        "one while warming up or without a mixture"
                    }
                ),
            ));
        }
        class_pops(&self.classes)?;
        self.counters.counters()?;
        Ok(())
    }

    /// Events learned into the state: into the classes, plus the buffered warm-up.
    pub fn events_learned(&self) -> u64 {
        self.classes.iter().map(|c| c.n).sum::<u64>() + self.warmup_events.len() as u64
    }

    /// One line for the log: events learned, status, per class n, weight and ln K mean.
    pub fn summary(&self) -> String {
        let status = match self.status {
            Status::Warmup => "warmup",
            Status::Online => "online",
            Status::NoMixture => "no_mixture",
        };
        let mut s = format!("{} events learned, status {status}", self.events_learned());
        if let Some(m) = &self.mixture {
            s.push_str(&format!(" ({} online updates)", m.n_updates));
        }
        s.push_str(", classes: ");
        let cls: Vec<String> = self
            .classes
            .iter()
            .map(|c| {
                match self
                    .mixture
                    .as_ref()
                    .and_then(|m| m.components.get(c.label))
                {
                    Some(m) => format!(
                        "{}: n {} w {:.3} K̄ {:.4} N/m",
                        c.label,
                        c.n,
                        m.weight,
                        m.mean.exp()
                    ),
                    None => format!("{}: n {}", c.label, c.n),
                }
            })
            .collect();
        s.push_str(&cls.join("; "));
        s
    }

    /// The state as pretty-printed JSON, after [`SorterState::validate`].
    ///
    /// # Errors
    /// The state is invalid (e.g. a non-finite number): nothing is written.
    pub fn to_json(&self) -> Result<String, StateInvalid> {
        self.validate()?;
        serde_json::to_string_pretty(self).map_err(|e| bad("(state)", e.to_string()))
    }

    /// Parses and validates a state file's text; errors name the field path.
    ///
    /// # Errors
    /// Not JSON, not a state of this format and version, a missing, unknown, null or
    /// out-of-range field, or a state that fails [`SorterState::validate`].
    pub fn from_json(text: &str) -> Result<SorterState, StateParseError> {
        // Format and version first, so that another file or version gets a plain answer.
        #[derive(Deserialize)]
        struct Header {
            format: Option<serde_json::Value>,
            version: Option<serde_json::Value>,
        }
        let header = serde_json::from_str::<Header>(text);
        if let Ok(h) = &header {
            let found = |v: &Option<serde_json::Value>| {
                v.as_ref()
                    .map_or_else(|| "missing".into(), |v| v.to_string())
            };
            if h.format.as_ref().and_then(|v| v.as_str()) != Some(STATE_FORMAT) {
                return Err(StateParseError::Format {
                    found: found(&h.format),
                });
            }
            if h.version.as_ref().and_then(|v| v.as_u64()) != Some(u64::from(STATE_VERSION)) {
                return Err(StateParseError::Version {
                    found: found(&h.version),
                });
            }
        }
        let de = &mut serde_json::Deserializer::from_str(text);
        let s: SorterState =
            serde_path_to_error::deserialize(de).map_err(|e| StateParseError::Field {
                path: e.path().to_string(),
                message: e.into_inner().to_string(),
                not_json: header.is_err(),
            })?;
        s.validate()?;
        Ok(s)
    }
}

impl Sorter {
    /// The learned state, to persist (`guvsort_io::state::write`). Allocates (a few kB): call it between
    /// events, not on the per-event path.
    pub fn snapshot(&self) -> SorterState {
        let warm =
            |ev: &mut dyn Iterator<Item = &Learn>| ev.map(WarmupEvent::of).collect::<Vec<_>>();
        let r = &self.refit;
        let refit = RefitPersist {
            accepted: r.accepted,
            next_at: r.next_at,
            runs: r.runs,
            changes: r.changes,
            reanchors: r.reanchors,
            last_change: r.last_change,
            last_gain: r.last_gain,
            reservoir: r.reservoir.iter().map(WarmupEvent::of_res).collect(),
        };
        let (status, mixture, warmup_events) = match &self.model {
            Model::Warmup(b) => (Status::Warmup, None, warm(&mut b.ev.iter())),
            Model::Fitting { fitted, during, .. } => (
                Status::Warmup,
                None,
                warm(&mut fitted.ev.iter().chain(during.ev.iter())),
            ),
            Model::Online(g) => (Status::Online, Some(g.state()), Vec::new()),
            Model::Disabled => (Status::NoMixture, None, Vec::new()),
        };
        let classes = self
            .classes
            .iter()
            .enumerate()
            .map(|(j, c)| ClassState {
                label: j,
                n: c.n,
                line: c.line.state(),
                ln_k_histogram: c.median.state(),
            })
            .collect();
        SorterState {
            format: STATE_FORMAT.into(),
            version: STATE_VERSION,
            instrument: self.cfg.instrument.clone(),
            status,
            mixture,
            warmup_events,
            refit,
            classes,
            counters: CounterState::of(&self.counters),
            reports: self.reports,
        }
    }

    /// Continues from a persisted state: the mixture, the classes' running fits and
    /// histograms, the warm-up buffer, the counters and the report index are replaced
    /// by the state's; the known measurements stay (their duplicate check starts
    /// afresh). Nothing changes when an error is returned.
    ///
    /// # Errors
    /// [`StateInvalid`] naming the field: the state fails [`SorterState::validate`], or
    /// does not fit this sorter's configuration (instrument, component count, status vs
    /// `stages.mixture`, `mixture.online`, `population.forgetting`).
    pub fn restore(&mut self, st: SorterState) -> Result<(), StateInvalid> {
        st.validate()?;
        let cfg = &self.cfg;
        if st.instrument != cfg.instrument {
            return Err(bad(
                "instrument",
                format!(
                    "{:?} in the state, {:?} in the config (a state of another instrument)",
                    st.instrument, cfg.instrument
                ),
            ));
        }
        match (st.status, cfg.stages.mixture) {
            (Status::NoMixture, true) => {
                return Err(bad(
                    "status",
                    "\"no_mixture\", but the config has stages.mixture = true",
                ))
            }
            (Status::Warmup | Status::Online, false) => {
                return Err(bad(
                    "status",
                    format!("{:?}, but the config has stages.mixture = false", st.status),
                ))
            }
            _ => {}
        }
        let phi = cfg.population.forgetting;
        for c in &st.classes {
            if c.line.phi != phi {
                return Err(bad(
                    format!("classes[{}].line.phi", c.label),
                    format!(
                        "{} in the state, population.forgetting = {phi} in the config",
                        c.line.phi
                    ),
                ));
            }
        }
        let classes = class_pops(&st.classes)?;
        let counters = st.counters.counters()?;
        let model = match st.status {
            Status::NoMixture => Model::Disabled,
            Status::Online => {
                let m = st
                    .mixture
                    .as_ref()
                    .expect("validated: online has a mixture");
                let k = m.components.len();
                match cfg.mixture.components {
                    Components::Fixed(want) if k != want => return Err(bad("mixture.components", format!("{k} components in the state, mixture.components = {{ fixed = {want} }} in the config"))),
                    Components::Auto { max } if k > max => return Err(bad("mixture.components", format!("{k} components in the state, mixture.components = {{ auto = {{ max = {max} }} }} in the config"))),
                    _ => {}
                }
                if let Some((key, s, c)) = params_differ(&m.params, &cfg.mixture.online) {
                    return Err(bad(format!("mixture.params.{key}"), format!("{s} in the state, mixture.online.{key} = {c} in the config (the statistics were learned with the state's)")));
                }
                Model::Online(Box::new(online_model(m)?))
            }
            Status::Warmup => {
                let n = cfg.warmup.events;
                let mut buf = WarmupBuf::new(n);
                buf.ev
                    .extend(st.warmup_events.iter().take(n).map(WarmupEvent::learn));
                Model::Warmup(buf)
            }
        };
        self.model = model;
        self.classes = classes;
        self.counters = counters;
        let r = &mut self.refit;
        (
            r.accepted,
            r.next_at,
            r.runs,
            r.changes,
            r.reanchors,
            r.last_change,
            r.last_gain,
        ) = (
            st.refit.accepted,
            st.refit.next_at,
            st.refit.runs,
            st.refit.changes,
            st.refit.reanchors,
            st.refit.last_change,
            st.refit.last_gain,
        );
        r.reservoir = Reservoir::new(self.cfg.refit.reservoir);
        for e in &st.refit.reservoir {
            r.reservoir.push(e.learn().res_event());
        }
        self.reports = st.reports;
        self.last_features = None;
        if let Model::Warmup(b) = &self.model {
            if b.ev.len() >= self.cfg.warmup.events {
                // The warm-up was complete (its fit was running at the snapshot): fit
                // again; the events that came during the fit are learned after it.
                self.start_fit();
                if let Model::Fitting { during, .. } = &mut self.model {
                    let rest = st
                        .warmup_events
                        .iter()
                        .skip(self.cfg.warmup.events)
                        .take(during.ev.capacity());
                    during.ev.extend(rest.map(WarmupEvent::learn));
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::measurement::Overrides;
    use crate::simulate::{simulate, Scene, SimMeasurement};
    use crate::sorter::SorterConfig;
    use guvsort_proto::{ContourEvent, MeasurementInfo, MediumCode, SortDecision};

    fn config(components: usize) -> SorterConfig {
        let mut cfg = SorterConfig::default();
        cfg.mixture.components = Components::Fixed(components);
        cfg.warmup.events = 200;
        cfg.warmup.background = false;
        cfg.refit.background = false;
        cfg.policy.deadline_us = 0;
        cfg
    }

    fn info(sim: &SimMeasurement) -> MeasurementInfo {
        let m = &sim.meta;
        let mut i = MeasurementInfo::new(
            1,
            m.pixel_size_um.unwrap(),
            m.flow_rate_ul_s.unwrap(),
            m.channel_width_um.unwrap(),
        );
        i.temperature_c = m.temperature_c.unwrap_or(f64::NAN);
        i.viscosity_mpa_s = m.viscosity_mpa_s.unwrap_or(f64::NAN);
        i.medium = match m.medium.as_deref() {
            Some("CellCarrierB") => MediumCode::CellCarrierB,
            Some("CellCarrier") => MediumCode::CellCarrier,
            Some("water") => MediumCode::Water,
            _ => MediumCode::Mc083,
        }
        .code();
        i
    }

    fn sorter(cfg: &SorterConfig, sim: &SimMeasurement) -> Sorter {
        let mut s = Sorter::new(cfg.clone(), None).unwrap();
        s.on_measurement(&info(sim), &Overrides::default()).unwrap();
        s
    }

    /// Decides and learns events `range` of `sim`; the decisions (send/recv times
    /// zeroed: they are clock readings).
    fn feed(
        s: &mut Sorter,
        sim: &SimMeasurement,
        range: std::ops::Range<usize>,
    ) -> Vec<SortDecision> {
        let mut ev = Box::new(ContourEvent::new(1, 0, 0, 0));
        range
            .map(|i| {
                let pts: Vec<(u16, u16)> = sim.events[i]
                    .contour
                    .iter()
                    .map(|p| (p.x as u16, p.y as u16))
                    .collect();
                ev.set_points(&pts).unwrap();
                ev.event_index = i as u64;
                let (mut d, l) = s.decide(&ev, 1);
                s.learn(l).unwrap();
                s.poll_background().unwrap();
                d.send_ns = 0;
                d.recv_ns = 0;
                d
            })
            .collect()
    }

    fn bits(d: &SortDecision) -> (u8, u16, i8, u32, u64, u32) {
        (
            d.verdict,
            d.reason,
            d.class,
            d.posterior.to_bits(),
            d.ln_k.to_bits(),
            d.flags,
        )
    }

    /// Snapshot after 700 events (online since event 200) → JSON → restore into a new
    /// sorter; the next 500 decisions, the running K of every class and the model are
    /// bit-identical to those of the sorter that was never stopped.
    #[test]
    fn snapshot_json_restore_gives_identical_decisions() {
        let sim = simulate(Scene::Mixed, 1200, 21);
        let cfg = config(3);
        let mut a = sorter(&cfg, &sim);
        feed(&mut a, &sim, 0..700);
        assert!(a.warmed_up());
        let json = a.snapshot().to_json().unwrap();
        // The only nulls are the refit's absent last change / gain, never a number.
        let numbers_only = json
            .replace("\"last_change\": null", "")
            .replace("\"last_gain\": null", "");
        assert!(
            !json.contains("NaN") && !numbers_only.contains("null"),
            "finite numbers only"
        );
        let st = SorterState::from_json(&json).unwrap();
        assert_eq!(st, a.snapshot(), "JSON round trip is exact");
        let mut b = sorter(&cfg, &sim);
        b.restore(st).unwrap();
        assert!(b.warmed_up(), "no new warm-up");
        assert_eq!(b.counters(), a.counters());
        let (da, db) = (feed(&mut a, &sim, 700..1200), feed(&mut b, &sim, 700..1200));
        let online = db
            .iter()
            .filter(|d| d.flags & guvsort_proto::decision_flags::HAS_POSTERIOR != 0)
            .count();
        assert!(online > 300, "{online} of 500 decided by the online model");
        assert!(db.iter().all(|d| d.reason != ReasonCode::WARMUP.code()));
        for (i, (x, y)) in da.iter().zip(&db).enumerate() {
            assert_eq!(bits(x), bits(y), "event {}", 700 + i);
        }
        let (ra, rb) = (a.report(), b.report());
        assert_eq!(ra.report_index, rb.report_index);
        let mut with_k = 0;
        for (i, (x, y)) in ra.classes().iter().zip(rb.classes()).enumerate() {
            assert_eq!(
                (
                    x.n,
                    x.weight.to_bits(),
                    x.lnk_mean.to_bits(),
                    x.lnk_sd.to_bits(),
                    x.k_running.to_bits(),
                    x.k_direct_median.to_bits(),
                    x.flags
                ),
                (
                    y.n,
                    y.weight.to_bits(),
                    y.lnk_mean.to_bits(),
                    y.lnk_sd.to_bits(),
                    y.k_running.to_bits(),
                    y.k_direct_median.to_bits(),
                    y.flags
                ),
                "class {i}"
            );
            if x.flags & guvsort_proto::class_flags::NO_K_RUNNING == 0 {
                with_k += 1;
                eprintln!(
                    "class {i}: n {}, running K {:.5} N/m (both)",
                    x.n, x.k_running
                );
            }
        }
        assert!(with_k >= 2, "two vesicle classes have a running K");
        assert_eq!(a.snapshot(), b.snapshot());
        assert_eq!((ra.events_in, rb.events_in), (1200, 1200));
    }

    /// A state taken during the warm-up resumes it: the fit comes at the same event and
    /// every decision equals the uninterrupted sorter's.
    #[test]
    fn warmup_state_resumes_the_warmup() {
        let sim = simulate(Scene::Mixed, 500, 22);
        let cfg = config(3);
        let mut a = sorter(&cfg, &sim);
        feed(&mut a, &sim, 0..120);
        let st = SorterState::from_json(&a.snapshot().to_json().unwrap()).unwrap();
        assert_eq!(st.status, Status::Warmup);
        assert!(
            st.warmup_events.len() > 50 && st.warmup_events.len() < 200,
            "{}",
            st.warmup_events.len()
        );
        let mut b = sorter(&cfg, &sim);
        b.restore(st).unwrap();
        assert!(!b.warmed_up());
        let (da, db) = (feed(&mut a, &sim, 120..500), feed(&mut b, &sim, 120..500));
        assert!(
            da.iter().any(|d| d.reason == ReasonCode::WARMUP.code())
                && da
                    .iter()
                    .any(|d| d.flags & guvsort_proto::decision_flags::HAS_POSTERIOR != 0)
        );
        for (i, (x, y)) in da.iter().zip(&db).enumerate() {
            assert_eq!(bits(x), bits(y), "event {}", 120 + i);
        }
    }

    fn online_state() -> (SorterConfig, SimMeasurement, SorterState) {
        let sim = simulate(Scene::Mixed, 400, 23);
        let cfg = config(3);
        let mut a = sorter(&cfg, &sim);
        feed(&mut a, &sim, 0..400);
        (cfg, sim, a.snapshot())
    }

    #[test]
    fn non_finite_numbers_are_refused_with_the_field() {
        let (_, _, st) = online_state();
        // Not written.
        let mut bad_state = st.clone();
        bad_state.mixture.as_mut().unwrap().components[1].m = f64::NAN;
        let e = bad_state.to_json().unwrap_err();
        assert_eq!(e.field, "mixture.components[1].m", "{e}");
        let mut bad_line = st.clone();
        bad_line.classes[2].line.s_ad = f64::INFINITY;
        assert!(bad_line
            .to_json()
            .unwrap_err()
            .to_string()
            .contains("classes[2].line"));
        // Not read: null (what serde_json makes of NaN), NaN, a number out of range.
        let json = st.to_json().unwrap();
        let v = st.mixture.as_ref().unwrap().components[1].m;
        let written = format!("\"m\": {}", serde_json::to_string(&v).unwrap());
        assert!(json.contains(&written), "{written}");
        for (replacement, what) in [
            ("\"m\": null", "null"),
            ("\"m\": NaN", "NaN"),
            ("\"m\": 1e999", "out of range"),
        ] {
            let text = json.replacen(&written, replacement, 1);
            let e = SorterState::from_json(&text).unwrap_err().to_string();
            eprintln!("{what}: {e}");
            assert!(
                e.contains("mixture.components[1].m"),
                "names the field: {e}"
            );
        }
        // A derived value edited by hand is noticed.
        let text = json.replacen(
            &format!(
                "\"weight\": {}",
                serde_json::to_string(&st.mixture.as_ref().unwrap().components[0].weight).unwrap()
            ),
            "\"weight\": 0.5",
            1,
        );
        let e = SorterState::from_json(&text).unwrap_err();
        assert!(
            e.to_string().contains("mixture.components[0].weight"),
            "{e}"
        );
        assert!(matches!(e, StateParseError::Invalid(_)), "{e:?}");
        // Torn or foreign files.
        let e = SorterState::from_json(&json[..json.len() / 2]).unwrap_err();
        assert!(e.to_string().starts_with("not valid JSON"), "{e}");
        assert!(matches!(e, StateParseError::Field { not_json: true, .. }));
        let e = SorterState::from_json("{\"populations\": []}").unwrap_err();
        assert!(e.to_string().starts_with("format"), "{e}");
        assert!(matches!(e, StateParseError::Format { .. }));
        // A version-1 file (before the refit) is refused too, and a newer one.
        for v in [1, 3] {
            let e = SorterState::from_json(&json.replacen(
                "\"version\": 2",
                &format!("\"version\": {v}"),
                1,
            ))
            .unwrap_err();
            assert!(e.to_string().starts_with(&format!("version: {v}")), "{e}");
            assert!(matches!(e, StateParseError::Version { .. }));
        }
    }

    #[test]
    fn a_state_that_does_not_fit_the_config_is_refused() {
        let (cfg, sim, st) = online_state();
        write_read_round_trip(&st);
        // Wrong component count.
        let mut s2 = sorter(&config(2), &sim);
        let e = s2.restore(st.clone()).unwrap_err();
        assert_eq!(e.field, "mixture.components");
        assert!(
            e.why.contains("3 components in the state") && e.why.contains("fixed = 2"),
            "{e}"
        );
        assert!(!s2.warmed_up(), "nothing changed on error");
        // Labels out of order.
        let mut swapped = st.clone();
        swapped.classes.swap(0, 1);
        assert_eq!(
            sorter(&cfg, &sim).restore(swapped).unwrap_err().field,
            "classes[0].label"
        );
        // One class short.
        let mut short = st.clone();
        short.classes.pop();
        assert_eq!(
            sorter(&cfg, &sim).restore(short).unwrap_err().field,
            "classes"
        );
        // Other online parameters, other forgetting, other instrument.
        let mut c = cfg.clone();
        c.mixture.online.lambda = 0.001;
        assert_eq!(
            sorter(&c, &sim).restore(st.clone()).unwrap_err().field,
            "mixture.params.lambda"
        );
        let mut c = cfg.clone();
        c.population.forgetting = 0.999;
        assert_eq!(
            sorter(&c, &sim).restore(st.clone()).unwrap_err().field,
            "classes[0].line.phi"
        );
        let mut c = cfg.clone();
        c.instrument = "rtdc2".into();
        assert_eq!(
            sorter(&c, &sim).restore(st.clone()).unwrap_err().field,
            "instrument"
        );
        // Counts that do not add up.
        let mut counts = st.clone();
        counts.counters.events_in += 1;
        assert_eq!(
            sorter(&cfg, &sim).restore(counts).unwrap_err().field,
            "counters.events_in"
        );
        let mut counts = st;
        counts.classes[1].n += 1;
        assert_eq!(
            sorter(&cfg, &sim).restore(counts).unwrap_err().field,
            "classes[1].n"
        );
    }

    /// The state through its JSON form and back (the file round trip, atomic write
    /// and stale temps are `guvsort_io::state`'s tests).
    fn write_read_round_trip(st: &SorterState) {
        let back = SorterState::from_json(&st.to_json().unwrap()).unwrap();
        assert_eq!(&back, st);
    }
}
