//! Criterion microbenchmarks of the per-event pipeline's stages, so that a change in
//! one stage shows up as a change in its own number (the end-to-end figures of
//! `guvsort bench` mix every stage with the transport and the machine's load).
//!
//! `cargo bench --bench pipeline` (add `-- --quick` for a fast pass). Absolute numbers
//! are the machine's; compare runs on one machine.

use criterion::{criterion_group, criterion_main, BatchSize, BenchmarkId, Criterion, Throughput};
use guvsort::features::FeatureExtractor;
use guvsort::mixture::{
    self, Components, FitOptions, Gmm, OnlineGmm, OnlineParams, MAX_COMPONENTS,
};
use guvsort::physics::laws::{ln_scale, DirectLaw};
use guvsort::physics::pixelation_offset;
use guvsort::service::{Sorter, SorterConfig};
use guvsort::simulate::ellipse_contour as ellipse;
use guvsort::simulate::{self, Scene};
use guvsort::trace::Tracer;
use guvsort::wire::{fill_event, measurement_info};
use guvsort_proto::ContourEvent;
use std::hint::black_box;

fn features(c: &mut Criterion) {
    let mut g = c.benchmark_group("features");
    let mut fx = FeatureExtractor::with_capacity(4096);
    for n in [64usize, 256, 1024, 4096] {
        let contour = ellipse(n);
        g.throughput(Throughput::Elements(1));
        g.bench_with_input(
            BenchmarkId::new("contour_points", n),
            &contour,
            |b, contour| b.iter(|| fx.compute(black_box(contour), 0.34).expect("valid contour")),
        );
    }
    g.finish();
}

fn tracing(c: &mut Criterion) {
    // An 80 × 250 frame (rows × columns, the RT-DC ROI) with one filled ellipse.
    let (w, h) = (250usize, 80usize);
    let mut mask = vec![0u8; w * h];
    for y in 0..h {
        for x in 0..w {
            let (dx, dy) = ((x as f64 - 120.3) / 22.0, (y as f64 - 40.2) / 19.0);
            if dx * dx + dy * dy <= 1.0 {
                mask[y * w + x] = 255;
            }
        }
    }
    let mut tr = Tracer::with_frame(w, h);
    let mut out = Vec::with_capacity(4096);
    c.bench_function("trace_mask_80x250", |b| {
        b.iter(|| {
            tr.trace(black_box(&mask), w, h, &mut out)
                .expect("one blob")
                .len
        })
    });
}

fn laws(c: &mut Criterion) {
    let law = DirectLaw::default();
    let s = ln_scale(6.3, 0.04, 20.0);
    c.bench_function("pixelation_and_direct_law", |b| {
        b.iter(|| {
            let a = black_box(100.0);
            let d = black_box(0.0121) - pixelation_offset(a, 0.34);
            law.ln_k(d, a, 20.0, s)
        })
    });
}

fn mixture_stages(c: &mut Criterion) {
    let warm = Gmm::new(
        vec![0.05, 0.5, 0.45],
        vec![-2.5, -1.4, 0.3],
        vec![0.55, 0.58, 1.17],
    )
    .expect("valid model");
    let online = OnlineGmm::from_model(&warm, OnlineParams::default()).expect("valid model");
    let mut post = [0.0; MAX_COMPONENTS];
    c.bench_function("posterior_3_components", |b| {
        b.iter(|| online.posterior(black_box(-1.2), &mut post))
    });
    let mut upd = online.clone();
    let mut x = -1.4f64;
    c.bench_function("online_update_3_components", |b| {
        b.iter(|| {
            x = if x > 0.0 { -1.6 } else { x + 0.37 };
            upd.update(black_box(x))
        })
    });
    // Batch EM on 2000 ln K values of a simulated mixed scene.
    let sim = simulate::simulate(Scene::Mixed, 2000, 7);
    let xs: Vec<f64> = sim
        .events
        .iter()
        .filter(|e| e.true_k.is_finite() && e.true_k > 0.0)
        .map(|e| e.true_k.ln())
        .collect();
    let opts = FitOptions {
        components: Components::Fixed(3),
        ..FitOptions::default()
    };
    let mut g = c.benchmark_group("batch_fit");
    g.sample_size(10);
    g.bench_function("em_3_components_2000_events", |b| {
        b.iter(|| mixture::fit(black_box(&xs), &opts).expect("fit"))
    });
    g.finish();
}

fn sorter(c: &mut Criterion) {
    // The whole per-event pipeline without transport, on real simulated contours, after
    // the warm-up (a prior model from a batch fit of another seed).
    let sim = simulate::simulate(Scene::Mixed, 4000, 3);
    let prior_sim = simulate::simulate(Scene::Mixed, 2000, 4);
    let mut cfg = SorterConfig::default();
    cfg.mixture.components = Components::Fixed(3);
    cfg.policy.deadline_us = 0;
    let prior = guvsort::study::prior_model(&prior_sim, &cfg).expect("prior fit");
    let mut s = Sorter::new(cfg, Some(prior)).expect("sorter");
    let info = measurement_info(1, &sim.meta, "bench");
    s.on_measurement(&info, &Default::default())
        .expect("measurement");
    let events: Vec<Box<ContourEvent>> = sim
        .events
        .iter()
        .map(|e| {
            let mut ev = Box::new(ContourEvent::new(1, 0, 0, 0));
            fill_event(&mut ev, &e.contour);
            ev
        })
        .collect();
    let mut idx = 0u64;
    let mut i = 0usize;
    c.bench_function("sorter_decide_and_learn", |b| {
        b.iter_batched_ref(
            || {
                let mut ev = events[i % events.len()].clone();
                i += 1;
                idx += 1;
                ev.event_index = idx;
                ev
            },
            |ev| {
                let (d, l) = s.decide(ev, 0);
                s.learn(l).expect("learn");
                d
            },
            BatchSize::SmallInput,
        )
    });
    // Issue 13's long contour: decide alone (as the bench's by-length row) on one
    // 1024-point ellipse, its index moved on each call.
    let mut long = Box::new(ContourEvent::new(1, 0, 0, 0));
    fill_event(&mut long, &ellipse(1024));
    c.bench_function("sorter_decide_1024_points", |b| {
        b.iter(|| {
            idx += 1;
            long.event_index = idx;
            let (d, l) = s.decide(black_box(&long), 0);
            black_box(l);
            d
        })
    });
}

criterion_group!(benches, features, tracing, laws, mixture_stages, sorter);
criterion_main!(benches);
