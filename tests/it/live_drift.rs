//! Drift: the `drift` scene's soft population steps from K = 0.18 to 0.30 N/m at event
//! n/2. Through the `Sorter` directly (decide → learn per event, as `serve` does, with
//! a report every `STEP` events), the running K of the vesicle class must follow.
//!
//! The running K is a collective-law fit on a running line fit with forgetting factor
//! φ (`population.forgetting`): events weigh φ^age, memory ≈ 1/(1 − φ) events. With
//! φ = 1 (the default: a whole measurement is one population) it never follows a step
//! — after 2000 events of each K it reports something in between. For a measurement
//! that may drift we choose **φ = 0.995** (memory ≈ 200 events, ≈ 0.1 s at 2000
//! events/s): the weight left on the pre-step events after m events is 0.995^m, 10 %
//! after ≈ 460 events, while ≈ 200 effective events keep the running K's scatter a few
//! per cent. 0.999 (memory 1000) needs ≈ 5× as long; 0.99 follows faster with twice the
//! scatter.
//!
//! Reference: the batch method (`analyze`, same events) on the post-step half alone —
//! what the running K should converge to. The truth (0.30 N/m) is printed alongside;
//! the collective law's own bias against the truth is not the running fit's business.
//!
//! A running K with a memory of ≈ 400 effective events, (Σw)²/Σw² = (1 + φ)/(1 − φ),
//! scatters: so the test does not ask for "within 10 % for good" on one seed (that is
//! luck: the band is ≈ 2σ of a scatter correlated over hundreds of events), but, per
//! seed, (a) the **lag**: events after the step until the running K is first within
//! 10 % of the post-step batch K — the pre-step events' share of the weight is φ^m, so
//! the gap (0.29 − 0.18)/0.29 ≈ 0.38 shrinks to 10 % at m = ln(0.1/0.38)/ln φ ≈ 270
//! events; (b) the **tracking error** over the last 1000 events, mean
//! |K_running/K_batch − 1|.
//!
//! Measured over 20 seeds (`examples/drift_study.rs`, release; scene `drift`, 4000
//! events, step at 2000, report every 10 events, no timing involved), with the online
//! defaults α = 1, λ = 5e-4: lag 200–690 events (seed 1: 290, as before the
//! deconvolved mixture and the refit); tracking error over the last 1000 events
//! 2.7–9.3 % (with α 0.6, λ 0.002: lag 180–560, tracking 2.2–8.1 % — the longer
//! mixture memory moves the class boundary after the step more slowly); φ = 1 ends
//! 19–27 % below the post-step batch K; "within 10 % for good" 780–2010 events, which
//! is why it is printed, not asserted. The test
//! runs seeds 1–4 (debug cost) and asserts 100 ≤ lag ≤ 800 (a lag under 100 would mean
//! the pre-step events weigh < 60 % too early: forgetting faster than φ says) and a
//! tracking error ≤ 10 %. With φ = 1 (seed 1) it ends ≈ 20 % below the post-step batch
//! K: it never follows.
#![cfg(any(feature = "iceoryx2", feature = "zenoh"))]

use guvsort::client;
use guvsort::measurement::Overrides;
use guvsort::mixture::Components;
use guvsort::service::{Sorter, SorterConfig};
use guvsort::simulate::{self, Scene, SimMeasurement};
use guvsort::study;
use guvsort_proto::ContourEvent;

const N: usize = 4000;
const STEP: usize = 10;
/// Events after the step within which the running K must first be within 10 % of the
/// post-step batch K (closed form ≈ 270; worst of 20 seeds 690).
const MAX_LAG: usize = 800;

fn drift_config(phi: f64) -> SorterConfig {
    study::drift_config(phi)
}

fn trajectory(sim: &SimMeasurement, phi: f64) -> Vec<(usize, f64)> {
    study::running_k_trajectory(sim, drift_config(phi), STEP).unwrap()
}

fn batch_k(sim: &SimMeasurement, range: std::ops::Range<usize>) -> f64 {
    study::batch_vesicle_k(sim, range, Components::Fixed(2))
        .unwrap()
        .expect("a vesicle class with a collective K")
}

/// Events after the step until the error vs `k_ref` stays under 10 % to the end.
fn recovery(traj: &[(usize, f64)], step_at: usize, k_ref: f64) -> Option<usize> {
    let last_bad = traj
        .iter()
        .filter(|(i, k)| *i > step_at && (k - k_ref).abs() / k_ref >= 0.10)
        .map(|(i, _)| *i)
        .max();
    match last_bad {
        None => Some(0),
        Some(i) if i >= traj.last().unwrap().0 => None,
        Some(i) => Some(i + STEP - step_at),
    }
}

#[test]
fn running_k_follows_a_step_with_forgetting() {
    for seed in 1..=4 {
        let sim = simulate::simulate(Scene::Drift, N, seed);
        let step_at = N / 2;
        assert_eq!(sim.params.k_after_step, Some(0.30));
        let k_before = batch_k(&sim, 0..step_at);
        let k_after = batch_k(&sim, step_at..N);
        let traj = trajectory(&sim, 0.995);
        let lag = lag(&traj, step_at, k_after);
        let err = tracking_error(&traj, N - 1000, k_after);
        println!(
            "seed {seed}: batch K before the step {k_before:.4} N/m, after {k_after:.4} N/m \
             (truth 0.18, 0.30); φ = 0.995: lag {lag:?} events, tracking error over the \
             last 1000 events {:.1} %, within 10 % for good {:?} events after the step",
            100.0 * err,
            recovery(&traj, step_at, k_after)
        );
        let lag = lag.unwrap_or_else(|| panic!("seed {seed}: φ = 0.995 never came within 10 %"));
        assert!(
            (100..=MAX_LAG).contains(&lag),
            "seed {seed}: lag {lag} events, outside [100, {MAX_LAG}]"
        );
        assert!(
            err <= 0.10,
            "seed {seed}: tracking error {err:.3} over the last 1000 events"
        );
        if seed == 1 {
            let end1 = trajectory(&sim, 1.0).last().unwrap().1;
            println!(
                "seed 1, φ = 1: running K at the end {end1:.4} N/m ({:+.1} % vs the post-step batch)",
                100.0 * (end1 / k_after - 1.0)
            );
            assert!(
                end1 / k_after - 1.0 < -0.15,
                "φ = 1 should not follow the step: ends at {end1} against {k_after}"
            );
        }
    }
}

/// Events after the step until the error vs `k_ref` is first under 10 %.
fn lag(traj: &[(usize, f64)], step_at: usize, k_ref: f64) -> Option<usize> {
    traj.iter()
        .find(|(i, k)| *i > step_at && (k - k_ref).abs() / k_ref < 0.10)
        .map(|(i, _)| i - step_at)
}

/// Mean |k / k_ref − 1| over the reports after event `from`.
fn tracking_error(traj: &[(usize, f64)], from: usize, k_ref: f64) -> f64 {
    let e: Vec<f64> = traj
        .iter()
        .filter(|(i, _)| *i > from)
        .map(|(_, k)| (k / k_ref - 1.0).abs())
        .collect();
    e.iter().sum::<f64>() / e.len() as f64
}

/// Fed one event after another in this thread, far faster than any paced feed: with
/// `warmup.wait_after = 300` the background warm-up fit is waited for once another 300
/// events have been decided WARMUP, so the warm-up ends within 600 accepted events
/// however slow the machine (a flow-controlled replay on a loaded debug build).
#[test]
fn background_warmup_waited_for_after_wait_after_events() {
    let sim = simulate::simulate(Scene::Mixed, 1500, 1);
    let mut cfg = drift_config(1.0);
    cfg.mixture.components = Components::Fixed(3);
    cfg.warmup.events = 300;
    cfg.warmup.background = true;
    cfg.warmup.wait_after = 300;
    let (s, warmup_decisions, _) = feed_counting_warmup(cfg, &sim);
    println!("background warm-up, wait_after 300: {warmup_decisions} WARMUP decisions");
    assert!(s.warmed_up());
    assert!(
        (300..=600).contains(&warmup_decisions),
        "{warmup_decisions} WARMUP decisions"
    );
}

/// By default (`warmup.wait_after = 0`) the hot path never waits for the background
/// warm-up fit: a paced feed would lose the events that arrive meanwhile (the demo at
/// 4000 events/s lost 795 of 2000 when it waited after 500). A 2000-event warm-up's
/// deconvolved EM takes ≥ 0.1 s in a release build; the 2000 events after it are decided
/// here in a few ms, so every one of them is still WARMUP, and the fit is then taken
/// by polling.
#[test]
fn background_warmup_is_never_waited_for_by_default() {
    let sim = simulate::simulate(Scene::Mixed, 4000, 2);
    let mut cfg = drift_config(1.0);
    cfg.mixture.components = Components::Fixed(3);
    cfg.warmup.events = 2000;
    cfg.warmup.background = true;
    assert_eq!(cfg.warmup.wait_after, 0, "the default");
    let t0 = std::time::Instant::now();
    let (mut s, warmup, classified) = feed_counting_warmup(cfg, &sim);
    let took = t0.elapsed();
    println!("default: {warmup} WARMUP, {classified} classified of 4000 in {took:?}");
    // With a wait (the old rule: after another warm-up's worth), the last `learn`
    // would have blocked until the fit was taken.
    assert!(
        !s.warmed_up(),
        "warmed up after 4000 events decided in {took:?}: either the hot path waited for the fit, or the fit of 2000 events was faster than 2000 decisions"
    );
    assert_eq!(classified, 0);
    assert!(warmup > 3000, "{warmup} WARMUP decisions");
    let t1 = std::time::Instant::now();
    while !s.warmed_up() {
        assert!(
            t1.elapsed() < std::time::Duration::from_secs(300),
            "the fit never finished"
        );
        std::thread::sleep(std::time::Duration::from_millis(5));
        s.poll_background().unwrap();
    }
    println!("fit taken {:?} after the last event", t1.elapsed());
}

/// Feeds `sim` into a new sorter of `cfg`, one event at a time; returns the sorter and
/// the numbers of WARMUP and of classified decisions.
fn feed_counting_warmup(cfg: SorterConfig, sim: &SimMeasurement) -> (Sorter, usize, usize) {
    let mut s = Sorter::new(cfg, None).unwrap();
    s.on_measurement(
        &client::measurement_info(1, &sim.meta, "drift"),
        &Overrides::default(),
    )
    .unwrap();
    let mut ev = Box::new(ContourEvent::new(1, 0, 0, 0));
    let (mut warmup, mut classified) = (0, 0);
    for (i, e) in sim.events.iter().enumerate() {
        ev.event_index = i as u64;
        ev.timestamp_ns = i as u64 + 1;
        client::fill_event(&mut ev, &e.contour);
        let (d, learn) = s.decide(&ev, 0);
        if d.reason == guvsort_proto::ReasonCode::WARMUP.code() {
            warmup += 1;
        }
        if d.class >= 0 {
            classified += 1;
        }
        s.learn(learn).unwrap();
    }
    (s, warmup, classified)
}
