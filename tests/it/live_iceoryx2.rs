//! The whole live path over iceoryx2 (issue 3): a simulated `mixed` measurement (2000
//! events, DOPC + SM/Chol + outliers) replayed into an in-process `serve`, decisions to
//! the replayer and to a gate, compared with the batch analysis of the same events.
#![cfg(feature = "iceoryx2")]

use crate::common::live::{self, Via};

#[test]
fn mixed_scene_over_iceoryx2_matches_the_batch_analysis() {
    let n = 2000;
    let sim = guvsort::simulate::simulate(guvsort::simulate::Scene::Mixed, n, 1);
    let via = Via::Iceoryx2;
    let cfg = live::config("live-iox-mixed", &via, 3);
    let r = live::run(&cfg, &via, &sim);
    let batch = live::batch(&sim, 3);
    live::check("iceoryx2", &r, &batch, n as u64);
}
