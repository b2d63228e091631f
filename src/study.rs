//! Seed studies of the live mixture: the sorter run in process over a simulated scene,
//! judged against the batch analysis of the same events — over many seeds, because a
//! mixture that is right on the test's seed can still be wrong on the users'.
//!
//! One run ([`run_seed`]): simulate `n` events of a scene; decide and learn each one
//! with a [`Sorter`] at the given settings (warm-up and refit in line, so that a run
//! is reproducible); at the end compare each vesicle class's running K (collective
//! law) with the batch method's K on all `n` events, and each event's live class with
//! its batch class. Used by `guvsort bench` (its seed section) and by the tests.

use crate::analysis::{self, AnalysisConfig, Role};
use crate::client::{fill_event, measurement_info};
use crate::features::FeatureExtractor;
use crate::measurement::{Measurement, Overrides};
use crate::mixture::{Components, MixtureKind};
use crate::service::{Sorter, SorterConfig};
use crate::simulate::{self, Scene, SceneParams};
use anyhow::{anyhow, Result};
use guvsort_proto::{ContourEvent, ReasonCode};
use serde::Serialize;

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
    fn params(&self) -> SceneParams {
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
    /// Model changes adopted, and the events_in of the last one.
    pub changes: u64,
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
    prior: Option<crate::mixture::Gmm>,
) -> Result<SeedRun> {
    let sim = simulate::simulate_with(sc.scene, sc.params(), n, seed);
    let meas =
        Measurement::resolve(&sim.meta, &Overrides::default()).map_err(|e| anyhow!("{e}"))?;
    let acfg = AnalysisConfig {
        components: cfg.mixture.components,
        seed: cfg.mixture.seed,
        mixture: cfg.mixture.model,
        shape_sd: cfg.mixture.shape_sd,
        ..AnalysisConfig::default()
    };
    let mut fx = FeatureExtractor::new();
    let feats: Vec<_> = sim
        .events
        .iter()
        .map(|e| {
            fx.compute(&e.contour, meas.pixel_size_um)
                .map(|f| analysis::Measured::from(&f))
        })
        .collect();
    let batch =
        analysis::analyze(&feats, &meas, &acfg).map_err(|e| anyhow!("batch analysis: {e}"))?;
    let (model, refit) = (cfg.mixture.model.name(), cfg.refit.enabled);
    let mut sorter = Sorter::new(cfg, prior)?;
    sorter.on_measurement(
        &measurement_info(1, &sim.meta, "study"),
        &Overrides::default(),
    )?;
    let mut ev = Box::new(ContourEvent::new(1, 0, 0, 0));
    let mut live: Vec<Option<(usize, u64)>> = vec![None; n];
    let mut nan_seen = false;
    for (i, e) in sim.events.iter().enumerate() {
        fill_event(&mut ev, &e.contour);
        ev.event_index = i as u64;
        let (d, l) = sorter.decide(&ev, 0);
        nan_seen |= !(d.ln_k.is_finite()
            && d.posterior.is_finite()
            && d.deform_corrected.is_finite()
            && d.area_um.is_finite());
        sorter.learn(l)?;
        if d.class >= 0 && d.reason != ReasonCode::WARMUP.code() {
            live[i] = Some((d.class as usize, sorter.model_changes()));
        }
    }
    let rep = sorter.report();
    let k_running: Vec<Option<f64>> = rep.classes().iter().map(|c| c.running_k()).collect();
    let k_batch: Vec<Option<f64>> = batch.populations.iter().map(|p| p.k_collective).collect();
    let vesicle: Vec<bool> = batch
        .populations
        .iter()
        .map(|p| p.role == Role::Vesicle)
        .collect();
    let err_batch = (k_running.len() == k_batch.len())
        .then(|| max_rel_err(&k_running, &k_batch, &vesicle))
        .flatten();
    let changes = sorter.model_changes();
    let agree_in = |only_after: bool, range: std::ops::Range<usize>| {
        let (mut a, mut t) = (0u64, 0u64);
        for (j, lc) in live.iter().enumerate().take(range.end).skip(range.start) {
            if let (Some((c, ch)), Some(bc)) = (lc, batch.per_event[j].class) {
                if only_after && *ch < changes {
                    continue;
                }
                t += 1;
                a += u64::from(*c == bc);
            }
        }
        (t > 0).then(|| a as f64 / t as f64)
    };
    let agree = |only_after: bool| agree_in(only_after, 0..n);
    let c = sorter.counters();
    Ok(SeedRun {
        scene: sc.label(),
        seed,
        n,
        model,
        refit,
        err_batch,
        changes,
        last_change_at: sorter.last_model_change().map(|c| c.at_event),
        agreement: agree(false),
        agreement_after_change: agree(true),
        agreement_by_quarter: (0..4)
            .map(|q| agree_in(false, q * n / 4..(q + 1) * n / 4))
            .collect(),
        refits: sorter.refits().0,
        reanchors: sorter.reanchors(),
        live_model: sorter.model().map(|g| parts(&g)),
        batch_model: batch.model.as_ref().map(parts),
        decisions: c.decided(),
        drops: c.dropped(),
        events_in: c.events_in,
        nan_seen,
        k_running,
        k_batch,
        vesicle,
    })
}

fn parts(g: &crate::mixture::Gmm) -> [Vec<f64>; 3] {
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
    /// Seeds whose running K ends within 2 % of the batch K (every vesicle class).
    pub within_2pct: usize,
    /// The worst seed and its error.
    pub worst_seed: Option<u64>,
    pub worst_err: Option<f64>,
    /// Lowest agreement after the last change, over seeds.
    pub min_agreement_after_change: Option<f64>,
    pub min_agreement: Option<f64>,
    /// Seeds with at least one model change, and the largest events_in at a last change.
    pub seeds_with_change: usize,
    pub max_last_change_at: Option<u64>,
}

/// Summarises the runs of one scene and setting.
pub fn summarise(runs: &[SeedRun]) -> Option<SeedSummary> {
    let first = runs.first()?;
    let errs: Vec<(u64, f64)> = runs
        .iter()
        .map(|r| (r.seed, r.err_batch.unwrap_or(f64::INFINITY)))
        .collect();
    let worst = errs.iter().copied().max_by(|a, b| a.1.total_cmp(&b.1));
    let minf =
        |f: &dyn Fn(&SeedRun) -> Option<f64>| runs.iter().filter_map(f).min_by(f64::total_cmp);
    Some(SeedSummary {
        scene: first.scene.clone(),
        model: first.model,
        refit: first.refit,
        seeds: runs.len(),
        within_2pct: errs.iter().filter(|e| e.1 <= 0.02).count(),
        worst_seed: worst.map(|w| w.0),
        worst_err: worst.map(|w| w.1).filter(|e| e.is_finite()),
        min_agreement_after_change: minf(&|r| r.agreement_after_change),
        min_agreement: minf(&|r| r.agreement),
        seeds_with_change: runs.iter().filter(|r| r.changes > 0).count(),
        max_last_change_at: runs.iter().filter_map(|r| r.last_change_at).max(),
    })
}

/// The settings of the drift study (`tests/live_drift.rs`, `examples/drift_study.rs`):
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
    let mut fx = FeatureExtractor::new();
    let feats: Vec<_> = sim.events[range]
        .iter()
        .map(|e| {
            fx.compute(&e.contour, meas.pixel_size_um)
                .map(|f| analysis::Measured::from(&f))
        })
        .collect();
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
