//! What the dashboard is fed with, and the bounded per-instrument state it keeps.
//! Compiled without the `dashboard` feature too, so the service can build updates
//! (and tests can check the state) without axum.

use guvsort_core::mixture::MixtureKind;
use guvsort_proto::{
    decision_flags, DropReason, ModelChangeSummary, PopulationReport, ReasonCode, SortDecision,
    Verdict,
};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, VecDeque};

/// One (down-sampled) event as the scatter and the histogram show it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DashboardEvent {
    pub event_index: u64,
    /// Area A, µm².
    pub area_um: f32,
    /// D after pixelation correction.
    pub deform_corrected: f32,
    /// ln K (K in N/m), direct law; `None` when censored or rejected.
    pub ln_k: Option<f32>,
    /// Mixture class, −1 none.
    pub class: i8,
    /// `guvsort_proto::Verdict` code.
    pub verdict: u8,
    /// `guvsort_proto::ReasonCode` code.
    pub reason: u16,
}

impl DashboardEvent {
    /// From a decision; `None` if it carries no area or corrected D (nothing to plot).
    pub fn from_decision(d: &SortDecision) -> Option<DashboardEvent> {
        let need = decision_flags::HAS_AREA | decision_flags::HAS_DEFORM;
        (d.flags & need == need).then(|| DashboardEvent {
            event_index: d.event_index,
            area_um: d.area_um,
            deform_corrected: d.deform_corrected,
            ln_k: d.ln_k().map(|v| v as f32),
            class: d.class,
            verdict: d.verdict,
            reason: d.reason,
        })
    }
}

/// Down-samples and batches the decision stream for the dashboard on the service side:
/// keeps every `keep_every`-th plottable decision and hands out one
/// [`DashboardUpdate::Events`] per `batch` kept events, so the feed carries a few
/// updates per second instead of one per event.
#[derive(Debug, Clone)]
pub struct EventBatcher {
    instrument: String,
    keep_every: u64,
    batch: usize,
    seen: u64,
    pending: Vec<DashboardEvent>,
}

impl EventBatcher {
    /// `keep_every` and `batch` of 0 count as 1.
    pub fn new(instrument: impl Into<String>, keep_every: u64, batch: usize) -> Self {
        let batch = batch.max(1);
        EventBatcher {
            instrument: instrument.into(),
            keep_every: keep_every.max(1),
            batch,
            seen: 0,
            pending: Vec::with_capacity(batch),
        }
    }

    /// Offers one decision; returns a full batch when there is one.
    pub fn push(&mut self, d: &SortDecision) -> Option<DashboardUpdate> {
        let e = DashboardEvent::from_decision(d)?;
        self.seen += 1;
        if !(self.seen - 1).is_multiple_of(self.keep_every) {
            return None;
        }
        self.pending.push(e);
        (self.pending.len() >= self.batch)
            .then(|| self.flush())
            .flatten()
    }

    /// The kept events not yet handed out (e.g. before a report), if any.
    pub fn flush(&mut self) -> Option<DashboardUpdate> {
        (!self.pending.is_empty()).then(|| DashboardUpdate::Events {
            instrument: self.instrument.clone(),
            events: std::mem::replace(&mut self.pending, Vec::with_capacity(self.batch)),
        })
    }
}

/// One population class as the dashboard shows it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClassView {
    pub class: u8,
    /// Events assigned.
    pub n: u64,
    /// Mixture weight.
    pub weight: f64,
    /// Mixture component: mean and sd of ln K (the report's `lnk_mean`, `lnk_sd`: with
    /// the deconvolved model the component of the *true* ln K, i.e. the population's
    /// spread without the measurement error; with the plain one of the measured ln K).
    pub lnk_mean: f64,
    pub lnk_sd: f64,
    /// Running (collective-law) K, N/m (`None` = not yet available), and its 95 % CI
    /// (`None` = unbounded).
    pub k_running: Option<f64>,
    pub k_ci_lo: Option<f64>,
    pub k_ci_hi: Option<f64>,
    /// Median of the per-event direct K, N/m.
    pub k_direct_median: Option<f64>,
    /// Running collective fit D = slope·A + intercept (A in µm²), if the service has one.
    pub fit_slope_per_um2: Option<f64>,
    pub fit_intercept: Option<f64>,
}

/// A population report as the dashboard shows it: the wire report plus what the
/// wire type does not carry (collective fit lines, latency, recorder drops, L).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DashboardReport {
    /// Sorter time, s.
    pub time_s: f64,
    pub report_index: u64,
    pub events_in: u64,
    /// Cumulative decisions by reason name (non-zero ones).
    pub decisions: Vec<(String, u64)>,
    /// Cumulative drops by reason name (non-zero ones).
    pub drops: Vec<(String, u64)>,
    /// The recorder's `record_dropped`.
    pub record_dropped: u64,
    /// Decision latency percentiles, µs.
    pub latency_p50_us: Option<f64>,
    pub latency_p999_us: Option<f64>,
    /// Channel width L, µm (places the law's validity box: A in [0.12, 0.56]·L²).
    pub channel_width_um: f64,
    /// Class that is sorted, if any.
    pub target_class: Option<u8>,
    pub classes: Vec<ClassView>,
    /// Mixture-model changes the sorter adopted so far (the report's `model_changes`).
    #[serde(default)]
    pub model_changes: u64,
    /// The last one (`None` while `model_changes` is 0). Boxed: most reports have none,
    /// and the update enum stays small.
    #[serde(default)]
    pub last_change: Option<Box<ModelChangeSummary>>,
    /// Which mixture the components are of, when the feeder knows it (`guvsort serve`
    /// does; the wire report does not carry it, so `guvsort monitor` leaves it `None`).
    /// Labels the histogram's curves: deconvolved components are the populations'
    /// spread of the true ln K, narrower than the measured values in the bars.
    #[serde(default)]
    pub mixture_model: Option<MixtureKind>,
}

/// Per-class extras for [`DashboardReport::from_report`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ClassFit {
    /// Collective fit D = slope·A + intercept.
    pub slope_per_um2: Option<f64>,
    pub intercept: Option<f64>,
}

impl DashboardReport {
    /// From the wire report. `fits[c]` is class `c`'s running collective fit (missing
    /// entries: none); latency percentiles and `record_dropped` as the service has them.
    pub fn from_report(
        r: &PopulationReport,
        channel_width_um: f64,
        fits: &[ClassFit],
        latency_us: (Option<f64>, Option<f64>),
        record_dropped: u64,
        target_class: Option<u8>,
    ) -> DashboardReport {
        let decisions = r
            .decisions
            .iter()
            .enumerate()
            .filter(|(_, &n)| n > 0)
            .map(|(i, &n)| {
                (
                    ReasonCode::from_u16(i as u16)
                        .map_or_else(|| format!("CODE_{i}"), |c| c.name().to_string()),
                    n,
                )
            })
            .collect();
        let drops = r
            .drops
            .iter()
            .enumerate()
            .filter(|(_, &n)| n > 0)
            .map(|(i, &n)| {
                (
                    DropReason::from_repr(i as u8)
                        .map_or_else(|| format!("CODE_{i}"), |c| c.name().to_string()),
                    n,
                )
            })
            .collect();
        // The wire report's own JSON view of the classes (the recording's log and
        // `serve --json` use it too), with the fit lines the wire does not carry.
        let classes = guvsort_proto::PopulationSummary::from(r)
            .classes
            .into_iter()
            .map(|c| {
                let finite = |v: Option<f64>| v.filter(|v| v.is_finite());
                let fit = fits.get(c.class as usize).copied().unwrap_or_default();
                ClassView {
                    class: c.class,
                    n: c.n,
                    weight: c.weight,
                    lnk_mean: c.lnk_mean,
                    lnk_sd: c.lnk_sd,
                    k_running: finite(c.k_running),
                    k_ci_lo: finite(c.k_ci_lo),
                    k_ci_hi: finite(c.k_ci_hi),
                    k_direct_median: finite(c.k_direct_median),
                    fit_slope_per_um2: fit.slope_per_um2,
                    fit_intercept: fit.intercept,
                }
            })
            .collect();
        DashboardReport {
            time_s: r.time_ns as f64 * 1e-9,
            report_index: r.report_index,
            events_in: r.events_in,
            decisions,
            drops,
            record_dropped,
            latency_p50_us: latency_us.0,
            latency_p999_us: latency_us.1,
            channel_width_um,
            target_class,
            classes,
            model_changes: r.model_changes,
            last_change: (r.model_changes > 0)
                .then(|| Box::new(ModelChangeSummary::from(&r.last_change))),
            mixture_model: None,
        }
    }

    /// The same report, saying which mixture its components are of.
    pub fn with_mixture_model(mut self, kind: MixtureKind) -> DashboardReport {
        self.mixture_model = Some(kind);
        self
    }

    fn decided(&self) -> u64 {
        self.decisions.iter().map(|(_, n)| n).sum()
    }

    fn sorted(&self) -> u64 {
        self.decisions
            .iter()
            .filter(|(r, _)| r == ReasonCode::SORT.name())
            .map(|(_, n)| n)
            .sum()
    }

    fn dropped(&self) -> u64 {
        self.drops.iter().map(|(_, n)| n).sum::<u64>() + self.record_dropped
    }
}

/// An update for the dashboard, for one instrument.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum DashboardUpdate {
    Report {
        instrument: String,
        report: DashboardReport,
    },
    Events {
        instrument: String,
        events: Vec<DashboardEvent>,
    },
}

impl DashboardUpdate {
    pub fn instrument(&self) -> &str {
        match self {
            DashboardUpdate::Report { instrument, .. }
            | DashboardUpdate::Events { instrument, .. } => instrument,
        }
    }
}

/// Per class at one point of the history.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ClassPoint {
    pub class: u8,
    /// Running K, `None` while the class has none yet.
    pub k: Option<f64>,
    pub lo: Option<f64>,
    pub hi: Option<f64>,
    pub weight: f64,
}

/// A mixture-model change on the time axes: attached to the history point of the
/// first report whose `model_changes` is higher than the previous report's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelChangeMarker {
    /// Changes adopted since the previous report: 1, unless refits were adopted faster
    /// than reports came (then `last` is the newest of them).
    pub new_changes: u64,
    /// The report's `model_changes`: the number of the newest change (1, 2, …).
    pub total: u64,
    /// The newest change: `at_event` (events_in when adopted), the refit snapshot's
    /// size, the gain in nats, and the old and new ln K means and weights by class.
    pub last: ModelChangeSummary,
}

/// One point of the time history, made from two successive reports.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HistoryPoint {
    pub time_s: f64,
    pub events_in: u64,
    /// Decisions per second by reason over the interval since the previous report.
    pub rates: Vec<(String, f64)>,
    /// Sorted / decided over the interval; `None` without decisions.
    pub sort_fraction: Option<f64>,
    /// Drops (transport + recorder) over the interval.
    pub drops: u64,
    pub latency_p50_us: Option<f64>,
    pub latency_p999_us: Option<f64>,
    pub classes: Vec<ClassPoint>,
    /// The report's `model_changes` (cumulative).
    #[serde(default)]
    pub model_changes: u64,
    /// Set when the mixture model changed since the previous report. Kept on the point,
    /// the markers are bounded by the history and drop out with it, and a delta carries
    /// them with its history points.
    #[serde(default)]
    pub model_change: Option<ModelChangeMarker>,
}

/// Limits of the kept state (memory is bounded by these however long it runs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// Recent events kept per instrument.
    pub events: usize,
    /// History points kept per instrument.
    pub history: usize,
    /// Instruments shown; updates for more are counted in `ignored`.
    pub instruments: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            events: 3000,
            history: 900,
            instruments: 16,
        }
    }
}

/// One instrument's panel.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Panel {
    pub events: VecDeque<DashboardEvent>,
    pub history: VecDeque<HistoryPoint>,
    pub report: Option<DashboardReport>,
    /// Updates received for this instrument.
    pub updates: u64,
}

impl Panel {
    /// The model-change markers in the kept history, oldest first, with the time of
    /// their history point (s).
    pub fn model_change_markers(&self) -> impl Iterator<Item = (f64, &ModelChangeMarker)> {
        self.history
            .iter()
            .filter_map(|p| p.model_change.as_ref().map(|m| (p.time_s, m)))
    }
}

/// Everything the page shows; what a newly connected page gets first.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Snapshot {
    pub instruments: BTreeMap<String, Panel>,
    /// Updates refused because the feed channel was full (sender side).
    pub feed_dropped: u64,
    /// Updates for instruments beyond [`Limits::instruments`].
    pub ignored: u64,
    pub limits_events: usize,
    pub limits_history: usize,
}

/// What changed for one instrument since the last delta.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PanelDelta {
    pub events: Vec<DashboardEvent>,
    pub history: Vec<HistoryPoint>,
    pub report: Option<DashboardReport>,
    pub updates: u64,
}

/// The state with its limits; applies updates and collects deltas for live clients.
#[derive(Debug, Clone)]
pub struct DashboardState {
    limits: Limits,
    snap: Snapshot,
    pending: BTreeMap<String, PanelDelta>,
}

impl DashboardState {
    pub fn new(limits: Limits) -> Self {
        let limits = Limits {
            events: limits.events.max(1),
            history: limits.history.max(2),
            instruments: limits.instruments.max(1),
        };
        DashboardState {
            limits,
            snap: Snapshot {
                limits_events: limits.events,
                limits_history: limits.history,
                ..Snapshot::default()
            },
            pending: BTreeMap::new(),
        }
    }

    pub fn snapshot(&self) -> &Snapshot {
        &self.snap
    }

    pub fn set_feed_dropped(&mut self, n: u64) {
        self.snap.feed_dropped = n;
    }

    /// Applies one update (ring buffers keep the newest `limits`).
    pub fn apply(&mut self, u: DashboardUpdate) {
        let id = u.instrument().to_string();
        if !self.snap.instruments.contains_key(&id)
            && self.snap.instruments.len() >= self.limits.instruments
        {
            self.snap.ignored += 1;
            return;
        }
        let lim = self.limits;
        let panel = self.snap.instruments.entry(id.clone()).or_default();
        let delta = self.pending.entry(id).or_default();
        panel.updates += 1;
        delta.updates = panel.updates;
        match u {
            DashboardUpdate::Events { events, .. } => {
                let skip = events.len().saturating_sub(lim.events);
                for e in events.into_iter().skip(skip) {
                    if panel.events.len() == lim.events {
                        panel.events.pop_front();
                    }
                    panel.events.push_back(e);
                    if delta.events.len() == lim.events {
                        delta.events.remove(0);
                    }
                    delta.events.push(e);
                }
            }
            DashboardUpdate::Report { report, .. } => {
                if let Some(prev) = &panel.report {
                    let dt = report.time_s - prev.time_s;
                    if dt > 0.0 && report.decided() >= prev.decided() {
                        let point = history_point(prev, &report, dt);
                        if panel.history.len() == lim.history {
                            panel.history.pop_front();
                        }
                        panel.history.push_back(point.clone());
                        if delta.history.len() == lim.history {
                            delta.history.remove(0);
                        }
                        delta.history.push(point);
                    }
                }
                delta.report = Some(report.clone());
                panel.report = Some(report);
            }
        }
    }

    /// The changes since the last call (empty if none).
    pub fn take_delta(&mut self) -> BTreeMap<String, PanelDelta> {
        std::mem::take(&mut self.pending)
    }
}

fn history_point(prev: &DashboardReport, r: &DashboardReport, dt: f64) -> HistoryPoint {
    let before: BTreeMap<&str, u64> = prev
        .decisions
        .iter()
        .map(|(k, n)| (k.as_str(), *n))
        .collect();
    let rates = r
        .decisions
        .iter()
        .map(|(k, n)| {
            (
                k.clone(),
                n.saturating_sub(*before.get(k.as_str()).unwrap_or(&0)) as f64 / dt,
            )
        })
        .collect();
    let decided = r.decided() - prev.decided();
    let sorted = r.sorted().saturating_sub(prev.sorted());
    // A lower count than before is a restarted sorter (no state): no change to mark.
    let new_changes = r.model_changes.saturating_sub(prev.model_changes);
    let model_change = match &r.last_change {
        Some(last) if new_changes > 0 => Some(ModelChangeMarker {
            new_changes,
            total: r.model_changes,
            last: ModelChangeSummary::clone(last),
        }),
        _ => None,
    };
    HistoryPoint {
        time_s: r.time_s,
        events_in: r.events_in,
        rates,
        sort_fraction: (decided > 0).then(|| sorted as f64 / decided as f64),
        drops: r.dropped().saturating_sub(prev.dropped()),
        latency_p50_us: r.latency_p50_us,
        latency_p999_us: r.latency_p999_us,
        classes: r
            .classes
            .iter()
            .map(|c| ClassPoint {
                class: c.class,
                k: c.k_running,
                lo: c.k_ci_lo,
                hi: c.k_ci_hi,
                weight: c.weight,
            })
            .collect(),
        model_changes: r.model_changes,
        model_change,
    }
}

/// The verdict name of a code, for labels.
pub fn verdict_name(code: u8) -> &'static str {
    Verdict::from_repr(code).map_or("?", |v| v.name())
}

#[cfg(test)]
mod tests {
    use super::*;
    use guvsort_proto::class_flags;
    use guvsort_proto::ClassStats;

    fn report(i: u64, t: f64, sorted: u64, other: u64) -> DashboardReport {
        convert(&wire(i, t, sorted, other))
    }

    fn convert(r: &PopulationReport) -> DashboardReport {
        let fits = [ClassFit {
            slope_per_um2: Some(4e-5),
            intercept: Some(0.001),
        }];
        DashboardReport::from_report(r, 20.0, &fits, (Some(12.0), None), 3, Some(1))
    }

    fn wire(i: u64, t: f64, sorted: u64, other: u64) -> PopulationReport {
        let mut r = PopulationReport::new(1, i, (t * 1e9) as u64);
        r.events_in = sorted + other;
        r.decisions[ReasonCode::SORT.code() as usize] = sorted;
        r.decisions[ReasonCode::NOT_TARGET.code() as usize] = other;
        r.n_classes = 2;
        for c in 0..2 {
            r.classes[c] = ClassStats {
                flags: class_flags::VALID | class_flags::CI_HI_UNBOUNDED,
                n: 10,
                weight: 0.5,
                lnk_mean: -1.0 + c as f64,
                lnk_sd: 0.5,
                k_running: 0.2 + c as f64,
                k_ci_lo: 0.1,
                k_ci_hi: 0.0,
                k_direct_median: 0.3,
                ..ClassStats::default()
            };
        }
        r
    }

    /// Report `i` at 0.5·i s, 40 decisions per report, with `changes` model changes so
    /// far, the last adopted at event `at` (old means −1, 0 → new −1.2, 0.3).
    fn with_changes(i: u64, changes: u64, at: u64) -> DashboardReport {
        let mut r = wire(i, i as f64 * 0.5, 10 * i, 30 * i);
        r.model_changes = changes;
        if changes > 0 {
            r.last_change = guvsort_proto::ModelChange {
                at_event: at,
                snapshot_events: 2000,
                old_n: 2,
                new_n: 2,
                ll_gain_nats: 31.5,
                ..Default::default()
            };
            r.last_change.old_mean[..2].copy_from_slice(&[-1.0, 0.0]);
            r.last_change.old_weight[..2].copy_from_slice(&[0.5, 0.5]);
            r.last_change.new_mean[..2].copy_from_slice(&[-1.2, 0.3]);
            r.last_change.new_weight[..2].copy_from_slice(&[0.4, 0.6]);
        }
        convert(&r)
    }

    fn feed(s: &mut DashboardState, r: DashboardReport) {
        s.apply(DashboardUpdate::Report {
            instrument: "a".into(),
            report: r,
        });
    }

    fn state(history: usize) -> DashboardState {
        DashboardState::new(Limits {
            events: 10,
            history,
            instruments: 1,
        })
    }

    /// (time of the point, marker) of every marked history point.
    fn markers(s: &DashboardState) -> Vec<(f64, ModelChangeMarker)> {
        s.snapshot().instruments["a"]
            .model_change_markers()
            .map(|(t, m)| (t, m.clone()))
            .collect()
    }

    #[test]
    fn report_conversion_keeps_absent_values_absent() {
        let r = report(0, 1.0, 5, 7);
        assert_eq!(
            r.decisions,
            vec![("SORT".to_string(), 5), ("NOT_TARGET".to_string(), 7)]
        );
        assert_eq!(r.classes.len(), 2);
        assert_eq!(r.classes[0].k_ci_hi, None);
        assert_eq!(r.classes[0].k_ci_lo, Some(0.1));
        assert_eq!(r.classes[0].fit_slope_per_um2, Some(4e-5));
        assert_eq!(r.classes[1].fit_slope_per_um2, None);
        let json = serde_json::to_string(&DashboardUpdate::Report {
            instrument: "a".into(),
            report: r.clone(),
        })
        .unwrap();
        assert!(
            json.starts_with(r#"{"type":"report","instrument":"a""#),
            "{json}"
        );
        let back: DashboardUpdate = serde_json::from_str(&json).unwrap();
        assert_eq!(
            back,
            DashboardUpdate::Report {
                instrument: "a".into(),
                report: r
            }
        );
    }

    #[test]
    fn batcher_keeps_every_nth_plottable_decision() {
        let ce = guvsort_proto::ContourEvent::new(1, 0, 0, 0);
        let mut b = EventBatcher::new("i", 3, 2);
        let mut got = Vec::new();
        for i in 0..20u64 {
            let mut d = SortDecision::new(&ce, Verdict::NoSort, ReasonCode::NOT_TARGET);
            d.event_index = i;
            d.area_um = 100.0;
            d.deform_corrected = 0.01;
            // Every fifth decision has nothing to plot (e.g. a rejected contour).
            if i % 5 != 4 {
                d.flags = decision_flags::HAS_AREA | decision_flags::HAS_DEFORM;
            }
            if let Some(DashboardUpdate::Events { events, .. }) = b.push(&d) {
                assert_eq!(events.len(), 2);
                got.extend(events.iter().map(|e| e.event_index));
            }
        }
        if let Some(DashboardUpdate::Events { events, .. }) = b.flush() {
            got.extend(events.iter().map(|e| e.event_index));
        }
        // Plottable: 0 1 2 3 5 6 7 8 10 11 12 13 15 16 17 18; every third of those.
        assert_eq!(got, vec![0, 3, 7, 11, 15, 18]);
        assert!(b.flush().is_none());
    }

    #[test]
    fn history_rates_and_bounded_memory() {
        let mut s = DashboardState::new(Limits {
            events: 50,
            history: 10,
            instruments: 2,
        });
        for i in 0..100u64 {
            s.apply(DashboardUpdate::Report {
                instrument: "a".into(),
                report: report(i, i as f64 * 0.5, 10 * i, 30 * i),
            });
            let ev = DashboardEvent {
                event_index: i,
                area_um: 100.0,
                deform_corrected: 0.01,
                ln_k: Some(-1.5),
                class: 1,
                verdict: 0,
                reason: 1,
            };
            s.apply(DashboardUpdate::Events {
                instrument: "a".into(),
                events: vec![ev; 3],
            });
        }
        s.apply(DashboardUpdate::Events {
            instrument: "b".into(),
            events: vec![],
        });
        s.apply(DashboardUpdate::Events {
            instrument: "c".into(),
            events: vec![],
        });
        let snap = s.snapshot();
        assert_eq!(snap.ignored, 1, "a third instrument beyond the limit");
        let a = &snap.instruments["a"];
        assert_eq!((a.events.len(), a.history.len(), a.updates), (50, 10, 200));
        assert_eq!(a.events.back().unwrap().event_index, 99);
        let h = a.history.back().unwrap();
        // 10 sorted and 30 others per 0.5 s.
        assert_eq!(
            h.rates,
            vec![("SORT".to_string(), 20.0), ("NOT_TARGET".to_string(), 60.0)]
        );
        assert_eq!(h.sort_fraction, Some(0.25));
        assert_eq!(h.drops, 0);
        let d = s.take_delta();
        assert_eq!(d["a"].events.len(), 50);
        assert_eq!(d["a"].history.len(), 10);
        assert!(s.take_delta().is_empty());
    }

    #[test]
    fn a_model_change_marks_exactly_the_history_point_of_its_report() {
        let mut s = state(100);
        // Reports 0..=4 without a change, 5..=11 announce one (adopted at event 190,
        // between report 4 at 160 events in and report 5 at 200).
        for i in 0..12u64 {
            let (n, at) = if i >= 5 { (1, 190) } else { (0, 0) };
            feed(&mut s, with_changes(i, n, at));
        }
        let a = &s.snapshot().instruments["a"];
        assert_eq!(a.history.len(), 11, "a point per report after the first");
        let m = markers(&s);
        assert_eq!(m.len(), 1, "one change, one marker: {m:?}");
        let (t, mk) = &m[0];
        assert_eq!(*t, 2.5, "at the point of report 5 (t = 0.5 s · 5)");
        let marked: Vec<usize> = (0..a.history.len())
            .filter(|&i| a.history[i].model_change.is_some())
            .collect();
        assert_eq!(marked, vec![4], "the point made from reports 4 and 5");
        assert_eq!((mk.new_changes, mk.total), (1, 1));
        assert_eq!(mk.last.at_event, 190);
        assert_eq!(mk.last.snapshot_events, 2000);
        assert_eq!(mk.last.ll_gain_nats, 31.5);
        assert_eq!(mk.last.old_mean, vec![-1.0, 0.0]);
        assert_eq!(mk.last.new_mean, vec![-1.2, 0.3]);
        assert_eq!(mk.last.old_weight, vec![0.5, 0.5]);
        assert_eq!(mk.last.new_weight, vec![0.4, 0.6]);
        // The cumulative count on every point, and on the report the panel shows.
        let counts: Vec<u64> = a.history.iter().map(|p| p.model_changes).collect();
        assert_eq!(counts, [0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 1]);
        assert_eq!(a.report.as_ref().unwrap().model_changes, 1);
        // The delta the page polls carries it with its point, in the JSON too.
        let d = s.take_delta();
        let dm: Vec<_> = d["a"]
            .history
            .iter()
            .filter_map(|p| p.model_change.as_ref().map(|m| (p.time_s, m.clone())))
            .collect();
        assert_eq!(dm, m);
        let json = serde_json::to_string(&d["a"]).unwrap();
        assert_eq!(json.matches("\"model_change\":{").count(), 1, "{json}");
        assert!(json.contains("\"at_event\":190"), "{json}");
        let back: PanelDelta = serde_json::from_str(&json).unwrap();
        assert_eq!(back, d["a"]);
        // Two changes within one report interval: one marker, counting both, showing
        // the newest.
        feed(&mut s, with_changes(12, 3, 470));
        let m = markers(&s);
        assert_eq!(m.len(), 2);
        assert_eq!(m[1].0, 6.0);
        assert_eq!(
            (m[1].1.new_changes, m[1].1.total, m[1].1.last.at_event),
            (2, 3, 470)
        );
    }

    #[test]
    fn no_marker_while_model_changes_is_unchanged() {
        let mut s = state(100);
        // A resumed sorter: changes from before, none while the dashboard watches.
        for i in 0..20u64 {
            feed(&mut s, with_changes(i, 4, 120));
        }
        assert!(markers(&s).is_empty());
        let a = &s.snapshot().instruments["a"];
        assert_eq!(a.history.len(), 19);
        assert!(a.history.iter().all(|p| p.model_changes == 4));
        let r = a.report.as_ref().unwrap();
        assert_eq!(r.model_changes, 4);
        assert_eq!(r.last_change.as_ref().map(|c| c.at_event), Some(120));
        // A sorter restarted without state counts from 0 again: no marker either.
        let mut s = state(100);
        for (i, n) in [(0u64, 2u64), (1, 2), (2, 0), (3, 0)] {
            feed(&mut s, with_changes(i, n, if n > 0 { 30 } else { 0 }));
        }
        assert!(markers(&s).is_empty());
        // No change ever: no last change in the report either.
        let r = with_changes(3, 0, 0);
        assert_eq!((r.model_changes, r.last_change), (0, None));
    }

    #[test]
    fn markers_fall_out_with_the_history_bound() {
        let mut s = state(10);
        feed(&mut s, with_changes(0, 0, 0));
        feed(&mut s, with_changes(1, 0, 0));
        feed(&mut s, with_changes(2, 1, 70)); // the point of report 2 is marked
        for i in 3..=11u64 {
            feed(&mut s, with_changes(i, 1, 70));
        }
        // 10 points (reports 2..=11): the marked one is the oldest kept.
        let a = &s.snapshot().instruments["a"];
        assert_eq!(a.history.len(), 10);
        assert_eq!(a.history.front().unwrap().time_s, 1.0);
        assert_eq!(markers(&s).len(), 1);
        assert_eq!(markers(&s)[0].0, 1.0);
        // One more report pushes it out, of the state and of the pending delta alike.
        feed(&mut s, with_changes(12, 1, 70));
        assert_eq!(s.snapshot().instruments["a"].history.len(), 10);
        assert!(markers(&s).is_empty());
        let d = s.take_delta();
        assert_eq!(d["a"].history.len(), 10);
        assert!(d["a"].history.iter().all(|p| p.model_change.is_none()));
        // The count survives on the report and on every point.
        let a = &s.snapshot().instruments["a"];
        assert_eq!(a.report.as_ref().unwrap().model_changes, 1);
        assert!(a.history.iter().all(|p| p.model_changes == 1));
    }

    #[test]
    fn mixture_kind_travels_with_the_report() {
        let r = report(0, 1.0, 1, 1);
        assert_eq!(r.mixture_model, None, "unknown unless the feeder says");
        let r = r.with_mixture_model(MixtureKind::Plain);
        let json = serde_json::to_string(&r).unwrap();
        assert!(json.contains("\"mixture_model\":\"plain\""), "{json}");
        // The class's component sd is the report's lnk_sd as is.
        assert_eq!(r.classes[0].lnk_sd, 0.5);
        let back: DashboardReport = serde_json::from_str(&json).unwrap();
        assert_eq!(back, r);
    }
}
