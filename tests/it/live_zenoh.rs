//! The whole live path over zenoh (issue 3): as `live_iceoryx2`, with the sorter
//! listening on its own free loopback TCP port and the replayer and gate connecting.
#![cfg(feature = "zenoh")]

use crate::common::live::{self, Via};

#[test]
fn mixed_scene_over_zenoh_matches_the_batch_analysis() {
    let n = 2000;
    let sim = guvsort::simulate::simulate(guvsort::simulate::Scene::Mixed, n, 1);
    let via = Via::Zenoh(format!("tcp/127.0.0.1:{}", live::free_port()));
    let cfg = live::config("live-zenoh-mixed", &via, 3);
    let r = live::run(&cfg, &via, &sim);
    let batch = live::batch(&sim, 3);
    live::check("zenoh", &r, &batch, n as u64);
}
