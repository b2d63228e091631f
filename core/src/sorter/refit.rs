//! The live mixture's background refit: a bounded reservoir of recent events, the
//! batch fit of `analyze` run on a snapshot of it off the hot path, and a proposal to
//! change the model only when the batch fit is clearly better than the local optimum
//! of the current model on the same events.
//!
//! # Why
//! On a mix of two vesicle kinds plus a few percent of outliers the three-component
//! likelihood is nearly flat between decompositions: the warm-up fit of the first
//! 500 events can put two components into one population and leave the outliers
//! unmodelled, and the online updates never leave that state (issue 10: running K off
//! by −78 % on one seed in eight). The outliers become identifiable only with more
//! events (≈ 1500 on that scene), so the sorter keeps checking as evidence grows.
//!
//! # Schedule
//! Counted in accepted events (those that reach the mixture). The first refit comes
//! `w` = `warmup.events` accepted events after the model was made (at 2·w after a
//! warm-up, at w after a prior or a restored state), then every w/2 up to 4·w, then
//! each gap a quarter of the count (w = 500: 1000, 1250, 1500, 1750, 2000, 2500, 3125,
//! 3906, …) up to `refit.every` (default 5000), which it keeps. A refit that is due
//! while the previous one still runs waits for it.
//!
//! Why w/2 up to 4·w: early on the batch optimum itself still moves with every few
//! hundred events (on `mixed` seed 12 the batch K of the soft class is 0.217, 0.222,
//! 0.216 and 0.211 N/m on the first 1500, 1750, 1900 and 2000 events), and the class
//! statistics follow the latest refit. Measured on 20 seeds × 5 scenes (2000 events,
//! deconvolved, `examples/seed_study.rs`): with gaps growing by a quarter from 2·w
//! (1000, 1250, 1562, 1952, …) `drift` had 19/20 seeds within 2 % of the batch K
//! (worst 2.3 %, seed 6); with this schedule 20/20 (worst 0.7 %), and `mixed` 19/20
//! (worst 2.22 % against 2.26 %), the other scenes unchanged at 20/20. The cost is one
//! more refit in the first 2000 events.
//!
//! # The criterion
//! On the snapshot (the reservoir's events, oldest first), the worker computes
//! 1. the full multi-start fit, as `analyze` does ([`fit_events`]), and
//! 2. the local optimum reached by EM from the current model ([`refine_events`]),
//!
//! and the gain `G = ½·(BIC_local − BIC_full)` in nats (with equal component counts
//! `G = n·(ℓ_full − ℓ_local)`, the log-likelihood ratio of the two optima). The refit
//! is proposed
//! 1. when `G > refit.min_gain_nats` (default 10: a likelihood ratio of
//!    e¹⁰ ≈ 22 000): the current model sits in another decomposition's basin; or
//! 2. when the current model itself classifies more than `refit.max_disagreement`
//!    (default 2 %) of the snapshot's events differently from the full fit **and**
//!    explains them worse than its own local optimum by more than
//!    `refit.min_deficit_nats_per_event` (default 0.02 nats per event: the deficit
//!    `ℓ_local − ℓ_current`).
//!
//! The second rule catches an online model that has crept into the right optimum's
//! basin without reaching it: its local optimum is the full fit's, so G ≈ 0, but its
//! own classes are still the old ones. That is what a sorter started from the wrong
//! model of issue 10 (two components in the soft population, outliers unmodelled)
//! looks like at its first refit: on 20 seeds of `mixed` G ≈ 0, 18–28 % of the
//! events in another class, a deficit of 0.08–0.16 nats per event
//! (`examples/wrong_start_study.rs`). The deficit is what tells it from a
//! well-decomposed stream whose class boundary merely moved: there the outlier
//! component, a few percent of the events, is weakly identified, and the optimum of a
//! 1000-event snapshot puts its weight anywhere between 0.03 and 0.12, so the current
//! model disagrees with it on 2–5 % of the events — while the likelihood is flat along
//! that direction, and the deficit stays at 0.0003–0.0084 nats per event (measured on
//! stationary `dopc` streams with a 1000-event reservoir and on the seed studies of
//! `mixed`, `drift` and `mixed` with 10 % outliers). That is the estimation noise of
//! a model made from a few hundred events, ≈ p/(2·m) for p parameters and m events
//! (0.008 for p = 8, m = 500). Without the deficit, such boundary shifts were adopted as
//! announced changes: 3 of 20 stationary `dopc` streams of 100 000 events changed (up
//! to 3 times; 5 of 20 with the schedule above), and every change of the 20-seed
//! studies of the defaults was one of them; with it none does
//! (`examples/stationary_study.rs`), and a wrong start is still replaced by exactly one
//! announced change within 1000 events on 20 of 20 seeds. A refit
//! that is not proposed still re-anchors the model at its local optimum (below), which
//! here is the full fit, so the boundary follows either way, unannounced.
//!
//! Comparing with the *local optimum* rather than with the online model itself is
//! what keeps a well-decomposed stream from flapping: the online model carries the
//! noise of its memory, worth tens of nats on a 5000-event snapshot, but its local
//! optimum is the full fit's optimum whenever the decomposition is the same, and then
//! G ≈ 0.
//!
//! # Adoption (in [`super::Sorter::learn`], between two events)
//! The new model's components are labelled by increasing mean — the rule of the
//! warm-up — so class 0 stays the outlier class and the last class the stiffest
//! (`policy.target = "stiff"` keeps its meaning). The online mixture restarts from the
//! new model; every class's running D(A) fit and direct-K median are rebuilt from the
//! snapshot's events, which the worker classified under the new model (so the hot
//! thread does not), and the few events accepted since the snapshot, classified in
//! line. Events older than the reservoir
//! (`refit.reservoir`, default 5000) no longer count in the per-class statistics after
//! a change: they were classified by the model now known to be wrong. Each change is
//! counted and described ([`ModelChangeInfo`]) in the report, the log, `serve --json`,
//! the state file and the dashboard. Adoption does not allocate (with a fixed component
//! count; a change of count under `components = { auto = … }` builds the new classes'
//! histograms once).
//!
//! # Re-anchoring (a refit that proposes no change)
//! The local optimum of the current model on the snapshot is the same decomposition
//! with the same labels, estimated from every event of the snapshot rather than the
//! online model's ≈ 500-event memory. The online model restarts from it (counted in
//! [`super::Sorter::reanchors`], not a model change: no class changes meaning, nothing
//! to announce), and while the snapshot still holds every accepted event (the first
//! `refit.reservoir` events of a run) the class statistics are rebuilt under it as
//! on adoption. Why: the running K of a class is sensitive to the few events at a
//! class boundary (a soft class next to a 4 % outlier class with a third of its K), and
//! those were classified by whichever model was live when they came. Measured on 20
//! seeds of `mixed` (2000 events, deconvolved, `examples/seed_study.rs`): seeds with
//! every vesicle class's running K within 2 % of the batch K 16/20 without
//! re-anchoring (worst 3.1 %), 19/20 with it (worst 2.3 %). After the first
//! `refit.reservoir` events only the model is re-anchored: rebuilding from the
//! reservoir then would turn a whole-measurement running K into a window of the last
//! `refit.reservoir` events.

use crate::mixture::model::{
    classify, fit_events, log_density, refine_events, FitEvent, MixtureKind,
};
use crate::mixture::{
    Components, DeconvOptions, FitOptions, Gmm, MixtureError, OnlineGmm, OnlineParams,
    MAX_COMPONENTS,
};
use serde::{Deserialize, Serialize};

pub use super::config::RefitSection;

/// The next refit point after one at `prev` accepted events: `w/2` more up to `4·w`,
/// then a quarter more; at most `every` more.
pub fn next_refit(prev: u64, warmup: u64, every: u64) -> u64 {
    let grow = if prev < 4 * warmup {
        warmup / 2
    } else {
        prev / 4
    }
    .max(1);
    prev + grow.min(every)
}

/// One accepted event as the reservoir keeps it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ResEvent {
    pub fit: FitEvent,
    /// Area (µm²) and corrected D, for the per-class D(A) fits.
    pub area_um: f64,
    pub deform_corrected: f64,
}

/// A ring buffer of the most recent accepted events; fixed capacity, allocated once.
#[derive(Debug, Clone)]
pub struct Reservoir {
    buf: Vec<ResEvent>,
    cap: usize,
    next: usize,
}

impl Reservoir {
    pub fn new(cap: usize) -> Reservoir {
        Reservoir {
            buf: Vec::with_capacity(cap),
            cap: cap.max(1),
            next: 0,
        }
    }
    pub fn capacity(&self) -> usize {
        self.cap
    }
    pub fn len(&self) -> usize {
        self.buf.len()
    }
    pub fn is_empty(&self) -> bool {
        self.buf.is_empty()
    }
    /// Adds an event, replacing the oldest when full. No allocation.
    pub fn push(&mut self, e: ResEvent) {
        if self.buf.len() < self.cap {
            self.buf.push(e);
        } else {
            self.buf[self.next] = e;
        }
        self.next = (self.next + 1) % self.cap;
    }
    /// The events, oldest first.
    pub fn iter(&self) -> impl Iterator<Item = &ResEvent> {
        let (a, b) = if self.buf.len() < self.cap {
            (&self.buf[..], &self.buf[..0])
        } else {
            (&self.buf[self.next..], &self.buf[..self.next])
        };
        a.iter().chain(b.iter())
    }
    /// Copies the events, oldest first, into `out` (cleared first; no allocation when
    /// `out` has the reservoir's capacity).
    pub fn copy_into(&self, out: &mut Vec<ResEvent>) {
        out.clear();
        out.extend(self.iter().copied());
    }
}

/// A model as fixed arrays (sent to the worker without allocating).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModelArrays {
    pub k: usize,
    pub w: [f64; MAX_COMPONENTS],
    pub mu: [f64; MAX_COMPONENTS],
    pub sd: [f64; MAX_COMPONENTS],
}

impl ModelArrays {
    pub fn to_gmm(&self) -> Result<Gmm, MixtureError> {
        Gmm::new_labelled(
            self.w[..self.k].to_vec(),
            self.mu[..self.k].to_vec(),
            self.sd[..self.k].to_vec(),
        )
    }
}

/// What the worker needs besides the events.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitSpec {
    pub kind: MixtureKind,
    pub components: Components,
    pub seed: u64,
    pub min_gain_nats: f64,
    pub max_disagreement: f64,
    pub min_deficit_nats_per_event: f64,
    /// The online model's parameters: the worker classifies the snapshot with the
    /// online model the sorter will install, built the same way.
    pub online: OnlineParams,
}

impl FitSpec {
    /// The fit of a scene config: `[mixture]` model, components and seed, `[refit]`
    /// criterion.
    pub fn of(cfg: &super::SorterConfig) -> FitSpec {
        FitSpec {
            kind: cfg.mixture.model,
            components: cfg.mixture.components,
            seed: cfg.mixture.seed,
            min_gain_nats: cfg.refit.min_gain_nats,
            max_disagreement: cfg.refit.max_disagreement,
            min_deficit_nats_per_event: cfg.refit.min_deficit_nats_per_event,
            online: cfg.mixture.online,
        }
    }

    /// The options of the full fit: those of `analyze`.
    pub fn options(&self) -> FitOptions {
        FitOptions {
            components: self.components,
            seed: self.seed,
            ..FitOptions::default()
        }
    }
}

/// The outcome of one refit.
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation {
    /// Events of the snapshot.
    pub n: usize,
    /// The full fit (sorted by mean) and its BIC.
    pub full: Gmm,
    pub bic_full: f64,
    /// The current model's local optimum (label order) and its BIC.
    pub local: Gmm,
    pub bic_local: f64,
    /// ½·(BIC_local − BIC_full), nats.
    pub gain_nats: f64,
    /// Share of the snapshot's events the current model puts in another class than
    /// the full fit.
    pub disagreement: f64,
    /// n·(ℓ_local − ℓ_current), nats: how much better the local optimum explains the
    /// snapshot than the current model itself.
    pub deficit_nats: f64,
    /// Whether the full fit should replace the current model.
    pub propose: bool,
}

impl Evaluation {
    /// The model the sorter installs: the full fit when proposed (a model change),
    /// else the current model's local optimum (a re-anchor, same labels).
    pub fn installs(&self) -> &Gmm {
        if self.propose {
            &self.full
        } else {
            &self.local
        }
    }
}

/// Runs the criterion of the module docs on `events` against `current`.
///
/// # Errors
/// The fits' errors (no events, …).
pub fn evaluate(
    events: &[ResEvent],
    current: &Gmm,
    spec: &FitSpec,
) -> Result<Evaluation, MixtureError> {
    let fe: Vec<FitEvent> = events.iter().map(|e| e.fit).collect();
    let opts = spec.options();
    let dopts = DeconvOptions::default();
    let full = fit_events(spec.kind, &fe, &opts, &dopts)?;
    let local = refine_events(spec.kind, &fe, current, &opts, &dopts)?;
    let gain_nats = 0.5 * (local.bic - full.bic);
    let mut post = [0.0; MAX_COMPONENTS];
    let differ = fe
        .iter()
        .filter(|e| {
            classify(spec.kind, current, e, &mut post)
                != classify(spec.kind, &full.model, e, &mut post)
        })
        .count();
    let ll_current: f64 = fe
        .iter()
        .filter_map(|e| log_density(spec.kind, current, e))
        .sum();
    let deficit_nats = local.log_likelihood * local.n_fit as f64 - ll_current;
    let disagreement = differ as f64 / fe.len().max(1) as f64;
    let deficit_per_event = deficit_nats / local.n_fit.max(1) as f64;
    let propose = gain_nats > spec.min_gain_nats
        || (disagreement > spec.max_disagreement
            && deficit_per_event > spec.min_deficit_nats_per_event);
    Ok(Evaluation {
        n: events.len(),
        propose,
        gain_nats,
        disagreement,
        deficit_nats,
        bic_full: full.bic,
        bic_local: local.bic,
        full: full.model,
        local: local.model,
    })
}

/// The snapshot buffers, which travel between the sorter and the worker so that the
/// hot thread never allocates them: the events, and their classes `(label, posterior)`
/// under the model the outcome installs.
pub struct Snapshot {
    pub events: Vec<ResEvent>,
    pub assign: Vec<(usize, f64)>,
}

impl Snapshot {
    /// Empty buffers for `cap` events.
    pub fn with_capacity(cap: usize) -> Snapshot {
        Snapshot {
            events: Vec::with_capacity(cap),
            assign: Vec::with_capacity(cap),
        }
    }
}

/// A job for the worker: the snapshot and the current model.
pub struct Job {
    pub snap: Snapshot,
    pub current: ModelArrays,
    /// The sorter's accepted-event count when the snapshot was taken.
    pub at_accepted: u64,
}

/// The worker's answer; `snap` is the job's buffers, returned for reuse, with
/// `snap.assign` filled (one entry per event) when `result` is `Ok`.
pub struct Outcome {
    pub snap: Snapshot,
    pub result: Result<Evaluation, MixtureError>,
    pub at_accepted: u64,
}

/// Runs a job (on the worker thread, or in line): the criterion, then the snapshot's
/// classes under the model the sorter will install — the full fit when it is
/// proposed, the local optimum of the current model (a re-anchor) otherwise — so that
/// the sorter rebuilds its class statistics without classifying them again.
pub fn run_job(job: Job, spec: &FitSpec) -> Outcome {
    let mut snap = job.snap;
    let result = job
        .current
        .to_gmm()
        .and_then(|g| evaluate(&snap.events, &g, spec))
        .and_then(|ev| {
            let g = OnlineGmm::from_model(ev.installs(), spec.online)?;
            snap.assign.clear();
            let mut post = super::NO_POST;
            for e in &snap.events {
                let f = &e.fit;
                snap.assign.push(super::classify_online(
                    &g, spec.kind, f.ln_k, f.censored, &f.obs, &mut post,
                ));
            }
            Ok(ev)
        });
    Outcome {
        snap,
        result,
        at_accepted: job.at_accepted,
    }
}

/// The worker thread: takes jobs, answers outcomes, ends when the sorter (the sending
/// side) is dropped.
pub struct Worker {
    pub tx: crossbeam_channel::Sender<Job>,
    pub rx: crossbeam_channel::Receiver<Outcome>,
}

/// Sets the calling thread's nice value (Linux, where nice is per thread; elsewhere a
/// no-op; a refusal is ignored and the thread keeps its priority). `refit.nice`, for
/// the refit worker.
///
/// The trade-off, measured with `serve` + `replay --rate max --window 32` over
/// iceoryx2 busy-poll on this 2-core VM (2000 events × 25 loops, two runs each): with
/// as many busy threads as cores, a refit at the sorter's priority takes a core from
/// `decide` (41 000–45 000 events/s, against 59 000–87 000 with the refit off); at
/// nice 19 it does not (65 000–69 000). But a nice-19 thread gets about 1.5 % of a core
/// that a nice-0 thread keeps busy, and a busy-polling sorter keeps its core busy at
/// any event rate: where the refit has no core of its own it then takes ~70× longer
/// (a debug-build test that waits for an adoption never saw one). So the default is
/// 0; 19 suits a machine where throughput at full load matters more than a prompt
/// refit. A paced stream is another case: there the serve loop lets a busy-polling
/// sorter sleep between events while a fit runs (`EventSource::yield_while_idle`), so
/// the fit gets that core's idle time at any nice value.
pub fn set_nice(nice: i32) {
    #[cfg(target_os = "linux")]
    // SAFETY: gettid takes no arguments; setpriority with a thread id only changes
    // that thread's nice value and reports failure through its return value.
    unsafe {
        let tid = libc::syscall(libc::SYS_gettid);
        let _ = libc::setpriority(libc::PRIO_PROCESS, tid as libc::id_t, nice);
    }
    #[cfg(not(target_os = "linux"))]
    let _ = nice;
}

impl Worker {
    /// Starts the thread, at nice `nice` ([`set_nice`]; 0 leaves it alone).
    ///
    /// # Errors
    /// The OS refused a thread.
    pub fn start(spec: FitSpec, nice: i32) -> std::io::Result<Worker> {
        let (tx, jobs) = crossbeam_channel::bounded::<Job>(1);
        let (done, rx) = crossbeam_channel::bounded::<Outcome>(1);
        std::thread::Builder::new()
            .name("guvsort-refit".into())
            .spawn(move || {
                if nice != 0 {
                    set_nice(nice);
                }
                for job in jobs.iter() {
                    if done.send(run_job(job, &spec)).is_err() {
                        break;
                    }
                }
            })?;
        Ok(Worker { tx, rx })
    }
}

/// One announced model change.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelChangeInfo {
    /// The sorter's events_in when the change was adopted.
    pub at_event: u64,
    /// Accepted events when the snapshot was taken, and the snapshot's size.
    pub at_accepted: u64,
    pub snapshot_events: u32,
    /// Gain of the new model over the local optimum of the old one, nats.
    pub ll_gain_nats: f64,
    pub old_n: u8,
    pub new_n: u8,
    /// ln K means and weights by label, entries beyond the count 0.
    pub old_mean: [f64; MAX_COMPONENTS],
    pub old_weight: [f64; MAX_COMPONENTS],
    pub new_mean: [f64; MAX_COMPONENTS],
    pub new_weight: [f64; MAX_COMPONENTS],
}

impl ModelChangeInfo {
    /// One line for the log.
    pub fn describe(&self) -> String {
        let fmt = |n: u8, m: &[f64], w: &[f64]| {
            (0..n as usize)
                .map(|j| format!("{:.2}@{:.0}%", m[j], 100.0 * w[j]))
                .collect::<Vec<_>>()
                .join(" ")
        };
        format!(
            "model change at event {} (snapshot of {} events): gain {:.1} nats; ln K means@weights {} → {}",
            self.at_event,
            self.snapshot_events,
            self.ll_gain_nats,
            fmt(self.old_n, &self.old_mean, &self.old_weight),
            fmt(self.new_n, &self.new_mean, &self.new_weight)
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mixture::deconv::DeformObs;

    fn ev(i: usize) -> ResEvent {
        ResEvent {
            fit: FitEvent {
                ln_k: i as f64,
                censored: false,
                obs: DeformObs {
                    d: 0.01,
                    b: 1.0,
                    c: 0.0,
                    sd_d: 1e-3,
                },
            },
            area_um: 100.0,
            deform_corrected: 0.01,
        }
    }

    #[test]
    fn reservoir_keeps_the_newest_in_order() {
        let mut r = Reservoir::new(4);
        for i in 0..3 {
            r.push(ev(i));
        }
        assert_eq!(
            r.iter().map(|e| e.fit.ln_k).collect::<Vec<_>>(),
            vec![0.0, 1.0, 2.0]
        );
        for i in 3..10 {
            r.push(ev(i));
        }
        assert_eq!(r.len(), 4);
        assert_eq!(
            r.iter().map(|e| e.fit.ln_k).collect::<Vec<_>>(),
            vec![6.0, 7.0, 8.0, 9.0]
        );
        let mut out = Vec::with_capacity(4);
        r.copy_into(&mut out);
        assert_eq!(out.len(), 4);
        assert_eq!(out[0].fit.ln_k, 6.0);
    }

    #[test]
    #[cfg(target_os = "linux")]
    fn set_nice_lowers_only_the_calling_thread() {
        let nice = || {
            // SAFETY: as in set_nice.
            unsafe {
                let tid = libc::syscall(libc::SYS_gettid);
                libc::getpriority(libc::PRIO_PROCESS, tid as libc::id_t)
            }
        };
        let before = nice();
        let inside = std::thread::spawn(move || {
            set_nice(19);
            nice()
        })
        .join()
        .unwrap();
        assert_eq!(inside, 19);
        assert_eq!(nice(), before, "only the calling thread is lowered");
    }

    #[test]
    fn schedule() {
        let mut p = 1000;
        let mut v = vec![p];
        for _ in 0..5 {
            p = next_refit(p, 500, 5000);
            v.push(p);
        }
        assert_eq!(v, vec![1000, 1250, 1500, 1750, 2000, 2500]);
        assert_eq!(next_refit(40_000, 500, 5000), 45_000);
        assert_eq!(next_refit(0, 500, 5000), 250);
    }
}
