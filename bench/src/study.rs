//! Seed studies of the live mixture: the sorter run in process over a simulated scene,
//! judged against the batch analysis of the same events — over many seeds, because a
//! mixture that is right on the test's seed can still be wrong on the users'.
//!
//! One run ([`run_seed`]): simulate `n` events of a scene; decide and learn each one
//! with a [`Sorter`] at the given settings (warm-up and refit in line, so that a run
//! is reproducible); at the end compare each vesicle class's running K (collective
//! law) with the batch method's K on all `n` events, and each event's live class with
//! its batch class. Used by `guvsort bench` (its seed section) and by the tests.
//!
//! [`drive`] is the one harness that feeds a simulation through a sorter; the
//! seed runs here and the bench's error-against-run-time curves both use it.

use anyhow::{anyhow, Result};
use guvsort_core::analysis::{self, Analysis, AnalysisConfig, Role};
use guvsort_core::features::ContourError;
use guvsort_core::measurement::{Measurement, Overrides};
use guvsort_core::mixture::{Components, Gmm, MixtureKind};
use guvsort_core::simulate::{self, Scene, SceneParams, SimMeasurement};
use guvsort_core::sorter::{Sorter, SorterConfig};
use guvsort_core::wire::{fill_event, measurement_info};
use guvsort_proto::{ContourEvent, ReasonCode};
use serde::Serialize;
use std::time::{Duration, Instant};

/// A scene of the study: a simulator scene, possibly with its outlier share changed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StudyScene {
    pub scene: Scene,
    /// `Some(f)`: the `unsteady` (convex outlier) fraction set to f.
    pub unsteady_fraction: Option<f64>,
}

impl StudyScene {
    pub fn plain(scene: Scene) -> StudyScene {
        StudyScene {
            scene,
            unsteady_fraction: None,
        }
    }
    pub fn label(&self) -> String {
        match self.unsteady_fraction {
            Some(f) => format!("{}-outliers{:.0}", self.scene.name(), 100.0 * f),
            None => self.scene.name().to_string(),
        }
    }
    /// A scene by name, as the study examples take it: a simulator scene name,
    /// `SCENE-outliersN` ([`label`](Self::label)'s form: the scene with N % outliers),
    /// or `mixed10` for `mixed-outliers10` (the issue-10 variant).
    ///
    /// # Errors
    /// The simulator's message for an unknown scene, or a bad outlier share.
    pub fn parse(name: &str) -> Result<StudyScene, String> {
        let name = if name == "mixed10" {
            "mixed-outliers10"
        } else {
            name
        };
        if let Some((scene, pct)) = name.rsplit_once("-outliers") {
            let pct: f64 = pct
                .parse()
                .ok()
                .filter(|p: &f64| (0.0..=100.0).contains(p))
                .ok_or_else(|| format!("{name:?}: the outlier share must be 0–100 (%)"))?;
            return scene
                .parse::<Scene>()
                .map(|scene| StudyScene {
                    scene,
                    unsteady_fraction: Some(pct / 100.0),
                })
                .map_err(|e| e.to_string());
        }
        name.parse::<Scene>()
            .map(StudyScene::plain)
            .map_err(|e| e.to_string())
    }
    /// The scene's simulation parameters, with this study's outlier share.
    pub fn params(&self) -> SceneParams {
        let mut p = self.scene.params();
        if let Some(f) = self.unsteady_fraction {
            p.unsteady_fraction = f;
        }
        p
    }
}

/// The components the study (and the bench) fits for a scene: 3 for the mix of two
/// vesicle kinds, 2 otherwise.
pub fn components_for(scene: Scene) -> Components {
    match scene {
        Scene::Mixed => Components::Fixed(3),
        _ => Components::Fixed(2),
    }
}

/// The outcome of one seed.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SeedRun {
    pub scene: String,
    pub seed: u64,
    pub n: usize,
    pub model: &'static str,
    pub refit: bool,
    /// Running K and batch K per class (N/m), and which classes are vesicle classes.
    pub k_running: Vec<Option<f64>>,
    pub k_batch: Vec<Option<f64>>,
    pub vesicle: Vec<bool>,
    /// max over vesicle classes of |K_run/K_batch − 1|; `None` when a class has no K
    /// or the class counts differ.
    pub err_batch: Option<f64>,
    /// Model changes adopted, and the events_in of the first and of the last one.
    pub changes: u64,
    pub first_change_at: Option<u64>,
    pub last_change_at: Option<u64>,
    /// Share of the events decided online (after warm-up) in the batch's class, over
    /// all of them and over those decided after the last model change.
    pub agreement: Option<f64>,
    pub agreement_after_change: Option<f64>,
    /// Agreement over the events decided online in each quarter of the run (by event
    /// index): where the disagreement sits.
    pub agreement_by_quarter: Vec<Option<f64>>,
    /// The live model at the end and the batch model, each as (weights, ln K means,
    /// sds) by label.
    pub live_model: Option<[Vec<f64>; 3]>,
    pub batch_model: Option<[Vec<f64>; 3]>,
    /// Refits run, and re-anchors among them.
    pub refits: u64,
    pub reanchors: u64,
    pub decisions: u64,
    pub drops: u64,
    pub events_in: u64,
    /// A NaN in any decision.
    pub nan_seen: bool,
    /// decide + learn time of the run, ms (in-line warm-up and refits included).
    pub compute_ms: f64,
}

/// The sorter settings of a run: the defaults, the scene's components, in-line
/// warm-up and refit (reproducible), no deadline.
pub fn config(scene: Scene, model: MixtureKind, refit: bool) -> SorterConfig {
    let mut cfg = SorterConfig {
        instrument: "study".into(),
        ..SorterConfig::default()
    };
    cfg.mixture.components = components_for(scene);
    cfg.mixture.model = model;
    cfg.policy.deadline_us = 0;
    cfg.warmup.background = false;
    cfg.refit.background = false;
    cfg.refit.enabled = refit;
    cfg
}

/// The batch method's settings that go with a sorter's: the same components, seed,
/// mixture model and shape scatter, the rest `analyze`'s defaults.
pub fn batch_config(cfg: &SorterConfig) -> AnalysisConfig {
    AnalysisConfig {
        components: cfg.mixture.components,
        seed: cfg.mixture.seed,
        mixture: cfg.mixture.model,
        shape_sd: cfg.mixture.shape_sd,
        ..AnalysisConfig::default()
    }
}

/// Per-event measured values of a contour, as [`analysis::analyze`] takes them.
pub type Features = Vec<Result<analysis::Measured, ContourError>>;

/// The resolved measurement of a simulation and its events' features.
///
/// # Errors
/// The simulation's metadata cannot be resolved.
pub fn features(sim: &SimMeasurement) -> Result<(Measurement, Features)> {
    let meas =
        Measurement::resolve(&sim.meta, &Overrides::default()).map_err(|e| anyhow!("{e}"))?;
    let feats = analysis::measure(
        sim.events.iter().map(|e| e.contour.as_slice()),
        meas.pixel_size_um,
    );
    Ok((meas, feats))
}

/// An event's live class after warm-up, and the model changes adopted before it was
/// decided; `None` for warm-up decisions and rejects.
pub type LiveClass = Option<(usize, u64)>;

/// What [`drive`] calls at a checkpoint: `(events so far, the sorter, their live
/// classes, decide + learn time so far)`.
pub type AtCheckpoint<'a> =
    dyn FnMut(usize, &mut Sorter, &[LiveClass], Duration) -> Result<()> + 'a;

/// What [`drive`] leaves: the sorter after the last event and what it decided.
pub struct Driven {
    pub sorter: Sorter,
    /// Per event.
    pub live: Vec<LiveClass>,
    /// A NaN in any decision.
    pub nan_seen: bool,
    /// decide + learn time over all events (in-line warm-up fit and refits included).
    pub compute: Duration,
    /// The events_in of the first adopted model change.
    pub first_change_at: Option<u64>,
}

/// The one harness of the live mixture: every event of `sim` decided and learned, in
/// order, by a [`Sorter`] with `cfg` (starting from `prior` when given, else with its
/// warm-up); each call timed. After every `every`-th event and after the last one
/// (`every` = 0: after the last only) `at(n, sorter, live[..n], compute so far)` runs,
/// outside the timing.
///
/// # Errors
/// The sorter cannot be built, the measurement is refused, a learn step fails, or `at`
/// fails.
pub fn drive(
    sim: &SimMeasurement,
    cfg: SorterConfig,
    prior: Option<Gmm>,
    every: usize,
    at: &mut AtCheckpoint<'_>,
) -> Result<Driven> {
    let n_total = sim.events.len();
    let mut sorter = Sorter::new(cfg, prior)?;
    sorter.on_measurement(
        &measurement_info(1, &sim.meta, "study"),
        &Overrides::default(),
    )?;
    let mut ev = Box::new(ContourEvent::new(1, 0, 0, 0));
    let mut live: Vec<LiveClass> = vec![None; n_total];
    let (mut nan_seen, mut compute, mut first_change_at) = (false, Duration::ZERO, None);
    for (i, e) in sim.events.iter().enumerate() {
        fill_event(&mut ev, &e.contour);
        ev.event_index = i as u64;
        let changes = sorter.model_changes();
        let t = Instant::now();
        let (d, l) = sorter.decide(&ev, 0);
        sorter.learn(l)?;
        compute += t.elapsed();
        nan_seen |= !(d.ln_k.is_finite()
            && d.posterior.is_finite()
            && d.deform_corrected.is_finite()
            && d.area_um.is_finite());
        if d.class >= 0 && d.reason != ReasonCode::WARMUP.code() {
            live[i] = Some((d.class as usize, changes));
        }
        if first_change_at.is_none() && sorter.model_changes() > 0 {
            first_change_at = sorter.last_model_change().map(|c| c.at_event);
        }
        let n = i + 1;
        if (every > 0 && n % every == 0) || n == n_total {
            at(n, &mut sorter, &live[..n], compute)?;
        }
    }
    Ok(Driven {
        sorter,
        live,
        nan_seen,
        compute,
        first_change_at,
    })
}

/// The running K (collective law) of each class of the sorter, N/m.
pub fn running_k(sorter: &mut Sorter) -> Vec<Option<f64>> {
    sorter
        .report()
        .classes()
        .iter()
        .map(|c| c.running_k())
        .collect()
}

/// The batch K (collective law) of each class, N/m.
pub fn batch_k(a: &Analysis) -> Vec<Option<f64>> {
    a.populations.iter().map(|p| p.k_collective).collect()
}

/// Which of the batch's classes are vesicle classes.
pub fn vesicle_classes(a: &Analysis) -> Vec<bool> {
    a.populations
        .iter()
        .map(|p| p.role == Role::Vesicle)
        .collect()
}

/// max over the batch's vesicle classes of |K_run/K_batch − 1|; `None` when the class
/// counts differ or a class has no K.
pub fn err_vs_batch(k_running: &[Option<f64>], a: &Analysis) -> Option<f64> {
    (k_running.len() == a.populations.len())
        .then(|| max_rel_err(k_running, &batch_k(a), &vesicle_classes(a)))
        .flatten()
}

/// Of the events in `live` decided after warm-up (after `since_changes` model
/// changes, when given), the share that the batch `a` puts in the same class.
pub fn agreement(live: &[LiveClass], a: &Analysis, since_changes: Option<u64>) -> Option<f64> {
    agreement_in(live, a, since_changes, 0..live.len())
}

/// [`agreement`] over the events with indices in `range`.
pub fn agreement_in(
    live: &[LiveClass],
    a: &Analysis,
    since_changes: Option<u64>,
    range: std::ops::Range<usize>,
) -> Option<f64> {
    let (mut agree, mut total) = (0u64, 0u64);
    for (j, lc) in live.iter().enumerate().take(range.end).skip(range.start) {
        if let (Some((c, ch)), Some(bc)) = (lc, a.per_event.get(j).and_then(|r| r.class)) {
            if since_changes.is_some_and(|s| *ch < s) {
                continue;
            }
            total += 1;
            agree += u64::from(*c == bc);
        }
    }
    (total > 0).then(|| agree as f64 / total as f64)
}

/// Runs one seed (module docs). `cfg` is usually [`config`].
///
/// # Errors
/// The simulation's metadata cannot be resolved, or the batch analysis fails.
pub fn run_seed(sc: StudyScene, seed: u64, n: usize, cfg: SorterConfig) -> Result<SeedRun> {
    run_seed_from(sc, seed, n, cfg, None)
}

/// As [`run_seed`], the sorter starting from `prior` (no warm-up) when given.
///
/// # Errors
/// As [`run_seed`].
pub fn run_seed_from(
    sc: StudyScene,
    seed: u64,
    n: usize,
    cfg: SorterConfig,
    prior: Option<Gmm>,
) -> Result<SeedRun> {
    let sim = simulate::simulate_with(sc.scene, sc.params(), n, seed);
    let (meas, feats) = features(&sim)?;
    let batch = analysis::analyze(&feats, &meas, &batch_config(&cfg))
        .map_err(|e| anyhow!("batch analysis: {e}"))?;
    let (model, refit) = (cfg.mixture.model.name(), cfg.refit.enabled);
    let mut k_running = Vec::new();
    let d = drive(&sim, cfg, prior, 0, &mut |_, s, _, _| {
        k_running = running_k(s);
        Ok(())
    })?;
    let changes = d.sorter.model_changes();
    let c = d.sorter.counters();
    Ok(SeedRun {
        scene: sc.label(),
        seed,
        n,
        model,
        refit,
        err_batch: err_vs_batch(&k_running, &batch),
        changes,
        first_change_at: d.first_change_at,
        last_change_at: d.sorter.last_model_change().map(|c| c.at_event),
        agreement: agreement(&d.live, &batch, None),
        agreement_after_change: agreement(&d.live, &batch, Some(changes)),
        agreement_by_quarter: (0..4)
            .map(|q| agreement_in(&d.live, &batch, None, q * n / 4..(q + 1) * n / 4))
            .collect(),
        refits: d.sorter.refits().0,
        reanchors: d.sorter.reanchors(),
        live_model: d.sorter.model().map(|g| parts(&g)),
        batch_model: batch.model.as_ref().map(parts),
        decisions: c.decided(),
        drops: c.dropped(),
        events_in: c.events_in,
        nan_seen: d.nan_seen,
        k_running,
        k_batch: batch_k(&batch),
        vesicle: vesicle_classes(&batch),
        compute_ms: d.compute.as_secs_f64() * 1e3,
    })
}

fn parts(g: &guvsort_core::mixture::Gmm) -> [Vec<f64>; 3] {
    [g.weights().to_vec(), g.means().to_vec(), g.sds().to_vec()]
}

/// max over the flagged classes of |run/reference − 1|; `None` when one is missing.
pub fn max_rel_err(
    run: &[Option<f64>],
    reference: &[Option<f64>],
    flagged: &[bool],
) -> Option<f64> {
    let mut worst: Option<f64> = None;
    for (i, v) in flagged.iter().enumerate() {
        if !v {
            continue;
        }
        let (Some(Some(k)), Some(Some(r))) = (run.get(i), reference.get(i)) else {
            return None;
        };
        let e = (k / r - 1.0).abs();
        worst = Some(worst.map_or(e, |w: f64| w.max(e)));
    }
    worst
}

/// Summary of many seeds of one scene and setting.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SeedSummary {
    pub scene: String,
    pub model: &'static str,
    pub refit: bool,
    pub seeds: usize,
    pub events: usize,
    /// Seeds whose running K ends within 2 % of the batch K (every vesicle class).
    pub within_2pct: usize,
    /// The worst seed and its error (`None`: that seed has a class without K, or
    /// other classes than the batch).
    pub worst_seed: Option<u64>,
    pub worst_err: Option<f64>,
    /// Lowest agreement with the batch's classes over seeds, and its seed: over all
    /// events decided after warm-up, and over those decided after the last change.
    pub min_agreement: Option<f64>,
    pub min_agreement_seed: Option<u64>,
    pub min_agreement_after_change: Option<f64>,
    pub min_agreement_after_change_seed: Option<u64>,
    /// Seeds with at least one model change; over them, the events_in at the first
    /// and at the last change (median and largest), and the most changes of a seed.
    pub seeds_with_change: usize,
    pub median_first_change_at: Option<u64>,
    pub max_first_change_at: Option<u64>,
    pub median_last_change_at: Option<u64>,
    pub max_last_change_at: Option<u64>,
    pub max_changes: u64,
    /// Seeds with a NaN in a decision, or events_in ≠ decisions + drops.
    pub seeds_with_nan: usize,
    pub seeds_unaccounted: usize,
}

fn median_u64(mut v: Vec<u64>) -> Option<u64> {
    v.sort_unstable();
    v.get(v.len() / 2).copied()
}

/// Summarises the runs of one scene and setting.
pub fn summarise(runs: &[SeedRun]) -> Option<SeedSummary> {
    let first = runs.first()?;
    let errs: Vec<(u64, f64)> = runs
        .iter()
        .map(|r| (r.seed, r.err_batch.unwrap_or(f64::INFINITY)))
        .collect();
    let worst = errs.iter().copied().max_by(|a, b| a.1.total_cmp(&b.1));
    let minf = |f: &dyn Fn(&SeedRun) -> Option<f64>| {
        runs.iter()
            .filter_map(|r| f(r).map(|v| (r.seed, v)))
            .min_by(|a, b| a.1.total_cmp(&b.1))
    };
    let (agree, agree_after) = (minf(&|r| r.agreement), minf(&|r| r.agreement_after_change));
    let firsts: Vec<u64> = runs.iter().filter_map(|r| r.first_change_at).collect();
    let lasts: Vec<u64> = runs.iter().filter_map(|r| r.last_change_at).collect();
    Some(SeedSummary {
        scene: first.scene.clone(),
        model: first.model,
        refit: first.refit,
        seeds: runs.len(),
        events: first.n,
        within_2pct: errs.iter().filter(|e| e.1 <= 0.02).count(),
        worst_seed: worst.map(|w| w.0),
        worst_err: worst.map(|w| w.1).filter(|e| e.is_finite()),
        min_agreement: agree.map(|a| a.1),
        min_agreement_seed: agree.map(|a| a.0),
        min_agreement_after_change: agree_after.map(|a| a.1),
        min_agreement_after_change_seed: agree_after.map(|a| a.0),
        seeds_with_change: runs.iter().filter(|r| r.changes > 0).count(),
        max_first_change_at: firsts.iter().copied().max(),
        median_first_change_at: median_u64(firsts),
        max_last_change_at: lasts.iter().copied().max(),
        median_last_change_at: median_u64(lasts),
        max_changes: runs.iter().map(|r| r.changes).max().unwrap_or(0),
        seeds_with_nan: runs.iter().filter(|r| r.nan_seen).count(),
        seeds_unaccounted: runs
            .iter()
            .filter(|r| r.events_in != r.decisions + r.drops)
            .count(),
    })
}

/// The settings of the drift study (`tests/it/live_drift.rs`, `examples/drift_study.rs`):
/// two components (outliers, vesicles), a 500-event in-line warm-up, the refit in line
/// (reproducible), no deadline, forgetting `phi` on the running K.
pub fn drift_config(phi: f64) -> SorterConfig {
    let mut cfg = SorterConfig {
        instrument: "drift".into(),
        ..SorterConfig::default()
    };
    cfg.mixture.components = Components::Fixed(2);
    cfg.warmup.events = 500;
    cfg.warmup.background = false;
    // The refit is part of following a step (a changed population is a changed
    // decomposition); in line, so that the trajectory is reproducible.
    cfg.refit.background = false;
    cfg.policy.deadline_us = 0;
    cfg.population.forgetting = phi;
    cfg
}

/// `(events so far, running K of the highest class)` every `every` events after the
/// warm-up, for a sorter with `cfg` fed `sim` in order (classes without a running K
/// yet are skipped).
///
/// # Errors
/// The sorter refuses the config, the measurement or a warm-up fit.
pub fn running_k_trajectory(
    sim: &simulate::SimMeasurement,
    cfg: SorterConfig,
    every: usize,
) -> Result<Vec<(usize, f64)>> {
    let info = measurement_info(1, &sim.meta, &cfg.instrument);
    let mut s = Sorter::new(cfg, None)?;
    s.on_measurement(&info, &Overrides::default())?;
    let mut ev = Box::new(ContourEvent::new(1, 0, 0, 0));
    let mut out = Vec::new();
    for (i, e) in sim.events.iter().enumerate() {
        ev.event_index = i as u64;
        ev.frame = e.frame;
        ev.timestamp_ns = i as u64 + 1;
        fill_event(&mut ev, &e.contour);
        let (_, learn) = s.decide(&ev, 0);
        s.learn(learn)?;
        if s.warmed_up() && (i + 1) % every.max(1) == 0 {
            let r = s.report();
            if let Some(k) = r.classes().last().and_then(|c| c.running_k()) {
                out.push((i + 1, k));
            }
        }
    }
    Ok(out)
}

/// The batch collective K of the highest vesicle population of `sim.events[range]`.
///
/// # Errors
/// The metadata cannot be resolved, or the analysis fails.
pub fn batch_vesicle_k(
    sim: &simulate::SimMeasurement,
    range: std::ops::Range<usize>,
    components: Components,
) -> Result<Option<f64>> {
    let meas =
        Measurement::resolve(&sim.meta, &Overrides::default()).map_err(|e| anyhow!("{e}"))?;
    let feats = analysis::measure(
        sim.events[range].iter().map(|e| e.contour.as_slice()),
        meas.pixel_size_um,
    );
    let a = analysis::analyze(
        &feats,
        &meas,
        &AnalysisConfig {
            components,
            ..AnalysisConfig::default()
        },
    )
    .map_err(|e| anyhow!("batch analysis: {e}"))?;
    Ok(a.populations
        .iter()
        .rev()
        .find(|p| p.role == Role::Vesicle)
        .and_then(|p| p.k_collective))
}

/// A prior model (the batch fit of `sim`) for a sorter with `cfg`'s components, so that
/// latency and compute are measured after the warm-up.
///
/// # Errors
/// The batch analysis failed or gave no model.
pub fn prior_model(sim: &SimMeasurement, cfg: &SorterConfig) -> Result<Gmm> {
    let (meas, feats) = features(sim)?;
    let acfg = AnalysisConfig {
        components: cfg.mixture.components,
        ..AnalysisConfig::default()
    };
    let a = analysis::analyze(&feats, &meas, &acfg).map_err(|e| anyhow!("{e}"))?;
    a.model
        .ok_or_else(|| anyhow!("the batch analysis gave no mixture model"))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// What `label` prints, `parse` reads back; `mixed10` is the issue-10 variant's
    /// short name; a share outside 0–100 % is refused with the name.
    #[test]
    fn scene_labels_parse_back() {
        let ten = StudyScene::parse("mixed10").unwrap();
        assert_eq!(
            (ten.scene, ten.unsteady_fraction),
            (Scene::Mixed, Some(0.10))
        );
        assert_eq!(ten.label(), "mixed-outliers10");
        for s in [ten, StudyScene::plain(Scene::Dopc)] {
            let back = StudyScene::parse(&s.label()).unwrap();
            assert_eq!(
                (back.scene, back.unsteady_fraction),
                (s.scene, s.unsteady_fraction)
            );
        }
        let e = StudyScene::parse("dopc-outliers150").unwrap_err();
        assert!(e.contains("dopc-outliers150") && e.contains("0–100"), "{e}");
        assert!(StudyScene::parse("nope-outliers5").is_err());
    }
}
