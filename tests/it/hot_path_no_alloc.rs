//! The live-service hot path must not allocate per event: online mixture posterior and
//! update, batch-model posteriors, the streaming line fit and the histogram median.
//! Checked with a counting global allocator (its own test binary, one test, counting
//! only on the test's thread).

use guvsort::mixture::{Gmm, OnlineGmm, OnlineParams, MAX_COMPONENTS};
use guvsort::population::{HistogramMedian, RunningLineFit};
use guvsort::rng::Rng;

use crate::alloc_count::allocs;

#[test]
fn hot_path_does_not_allocate() {
    let warm = Gmm::new(
        vec![0.05, 0.5, 0.45],
        vec![-2.5, -1.4, 0.3],
        vec![0.55, 0.58, 1.17],
    )
    .unwrap();
    let mut online = OnlineGmm::from_model(
        &warm,
        OnlineParams {
            starve_patience: 50,
            starve_weight: 0.03,
            reseed_weight: 0.04,
            ..OnlineParams::default()
        },
    )
    .unwrap();
    let mut line = RunningLineFit::new(0.999).unwrap();
    let mut median = HistogramMedian::for_ln_k();
    let mut rng = Rng::new(1);
    let mut post = [0.0; MAX_COMPONENTS];
    let mut post_slice = [0.0; MAX_COMPONENTS];
    let mut sink = 0.0;
    let before = allocs();
    for i in 0..20_000 {
        // A stream that starves component 0, so re-seeding runs too.
        let x = if i % 2 == 0 {
            -1.4 + 0.5 * rng.normal()
        } else {
            0.3 + rng.normal()
        };
        let (c, p) = online.posterior(x, &mut post);
        let (c2, _) = online.update(x);
        let c3 = warm.posteriors(x, &mut post_slice);
        sink += warm.log_pdf(x) + p + (c + c2 + c3) as f64;
        line.update(
            60.0 + 165.0 * rng.uniform(),
            0.01 + 1e-3 * rng.normal(),
            1.0,
        );
        median.update(x);
        if let Some(f) = line.fit() {
            sink += f.slope;
        }
        if let Some(m) = median.median() {
            sink += m.value;
        }
    }
    let after = allocs();
    assert!(sink.is_finite());
    assert!(online.reseeds() > 0, "re-seeding was exercised");
    assert_eq!(after - before, 0, "allocations on the hot path");
    // The counter does count: a snapshot for a report allocates.
    let snapshot = online.model();
    assert!(allocs() > after && snapshot.n_components() == 3);
}
