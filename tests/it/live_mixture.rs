//! The live mixture finds the batch's decomposition and keeps it (issue 10): a sorter
//! started from a deliberately wrong model announces one change and ends on the
//! batch's K; a stationary, well-decomposed stream causes no change; decide + learn
//! do not allocate, also while a refit runs and across an adoption.

use guvsort::client::{fill_event, measurement_info};
use guvsort::measurement::Overrides;
use guvsort::mixture::{Gmm, MixtureKind};
use guvsort::service::Sorter;
use guvsort::simulate::{simulate, Scene};
use guvsort::study::{self, StudyScene};
use guvsort_proto::ContourEvent;

use crate::alloc_count::allocs;

/// The failure of issue 10: two components in the soft (DOPC-like) population, the
/// outliers unmodelled.
fn wrong_model() -> Gmm {
    Gmm::new(
        vec![0.25, 0.25, 0.5],
        vec![-1.95, -1.45, 0.9],
        vec![0.2, 0.2, 0.3],
    )
    .unwrap()
}

#[test]
fn a_wrong_model_is_replaced_once_and_announced_then_k_matches_the_batch() {
    for model in [MixtureKind::Deconvolved, MixtureKind::Plain] {
        let cfg = study::config(Scene::Mixed, model, true);
        let r = study::run_seed_from(
            StudyScene::plain(Scene::Mixed),
            3,
            2000,
            cfg,
            Some(wrong_model()),
        )
        .unwrap();
        eprintln!("{model:?}: {r:?}");
        assert_eq!(r.changes, 1, "{model:?}: one announced change");
        assert!(
            r.last_change_at.unwrap() <= 1000,
            "{model:?}: the change within 1000 events ({:?})",
            r.last_change_at
        );
        let e = r.err_batch.expect("every vesicle class has a running K");
        assert!(
            e <= 0.02,
            "{model:?}: running K {:?} vs batch {:?}: {:.2} %",
            r.k_running,
            r.k_batch,
            100.0 * e
        );
        assert!(
            r.agreement_after_change.unwrap() >= 0.99,
            "{model:?}: agreement after the change {:?}",
            r.agreement_after_change
        );
        assert_eq!(r.events_in, r.decisions + r.drops);
        assert!(!r.nan_seen);
    }
}

/// Default settings on the `mixed` seeds whose running K ended 2.1 % (seed 7) and
/// 3.1 % (seed 15) from the batch before refits re-anchored the model and rebuilt the
/// class statistics (the soft class's K hangs on the few events at its boundary with
/// the outliers): every vesicle class within 2 % of the batch K of the same events.
/// Over 20 seeds (`examples/seed_study.rs`): 19/20 within 2 %, worst 2.3 %.
#[test]
fn reanchored_classes_end_on_the_batch_k() {
    for seed in [7, 15] {
        let cfg = study::config(Scene::Mixed, MixtureKind::Deconvolved, true);
        let r = study::run_seed(StudyScene::plain(Scene::Mixed), seed, 2000, cfg).unwrap();
        eprintln!(
            "seed {seed}: running K {:?} batch {:?} reanchors {} changes {}",
            r.k_running, r.k_batch, r.reanchors, r.changes
        );
        assert!(r.reanchors >= 1, "seed {seed}: refits re-anchored");
        let e = r.err_batch.expect("every vesicle class has a running K");
        assert!(e <= 0.02, "seed {seed}: {:.2} % from the batch", 100.0 * e);
        assert_eq!(r.events_in, r.decisions + r.drops);
        assert!(!r.nan_seen);
    }
}

/// 100 000 events of a stationary, well-decomposed stream (a DOPC-like measurement
/// of 5000 distinct events, replayed 20 times under new event indices; a reservoir of
/// 1000 keeps the debug-build test short): refits run,
/// none is adopted.
#[test]
fn a_stationary_stream_causes_no_change() {
    let sim = simulate(Scene::Dopc, 5000, 21);
    let mut cfg = study::config(Scene::Dopc, MixtureKind::Deconvolved, true);
    cfg.refit.reservoir = 1000;
    let mut s = Sorter::new(cfg, None).unwrap();
    s.on_measurement(
        &measurement_info(1, &sim.meta, "study"),
        &Overrides::default(),
    )
    .unwrap();
    let mut ev = Box::new(ContourEvent::new(1, 0, 0, 0));
    for i in 0..100_000usize {
        fill_event(&mut ev, &sim.events[i % sim.events.len()].contour);
        ev.event_index = i as u64;
        let (_, l) = s.decide(&ev, 0);
        s.learn(l).unwrap();
    }
    let (runs, gain) = s.refits();
    eprintln!(
        "refits {runs}, last gain {gain:?} nats, changes {}",
        s.model_changes()
    );
    assert!(runs >= 20, "refits ran: {runs}");
    assert_eq!(s.model_changes(), 0, "no change on a stationary stream");
    // Every refit re-anchored the online model in the same decomposition instead.
    assert_eq!(s.reanchors(), runs, "re-anchors");
    let c = s.counters();
    assert_eq!(c.events_in, c.decided() + c.dropped());
}

#[test]
fn decide_and_learn_do_not_allocate_during_a_refit_and_across_an_adoption() {
    let sim = simulate(Scene::Mixed, 4000, 3);
    let mut cfg = study::config(Scene::Mixed, MixtureKind::Deconvolved, true);
    cfg.refit.background = true;
    let mut s = Sorter::new(cfg, Some(wrong_model())).unwrap();
    s.on_measurement(
        &measurement_info(1, &sim.meta, "study"),
        &Overrides::default(),
    )
    .unwrap();
    let mut ev = Box::new(ContourEvent::new(1, 0, 0, 0));
    let mut sink = 0.0;
    // A few events before counting: nothing here is lazy, but the first calls of the
    // standard library (thread-locals, the clock) may set themselves up.
    for i in 0..20 {
        fill_event(&mut ev, &sim.events[i].contour);
        ev.event_index = i as u64;
        let (d, l) = s.decide(&ev, 0);
        sink += d.ln_k;
        s.learn(l).unwrap();
    }
    let before = allocs();
    let mut saw_running = false;
    let mut i = 20usize;
    // Until the refit has been adopted (bounded: the events are reused under new
    // indices while the background fit runs).
    while s.model_changes() == 0 && i < 400_000 {
        fill_event(&mut ev, &sim.events[i % sim.events.len()].contour);
        ev.event_index = i as u64;
        let (d, l) = s.decide(&ev, 0);
        sink += d.ln_k;
        s.learn(l).unwrap();
        saw_running |= s.refit_running();
        i += 1;
    }
    // And a few hundred more after it.
    for _ in 0..500 {
        fill_event(&mut ev, &sim.events[i % sim.events.len()].contour);
        ev.event_index = i as u64;
        let (d, l) = s.decide(&ev, 0);
        sink += d.ln_k;
        s.learn(l).unwrap();
        i += 1;
    }
    let n = allocs() - before;
    assert!(sink.is_finite());
    assert!(
        saw_running,
        "a refit ran in the background during the counted calls"
    );
    assert_eq!(s.model_changes(), 1, "the wrong model was replaced");
    assert_eq!(n, 0, "{n} allocations in {} decide + learn calls", i - 20);
}
