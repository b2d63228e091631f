//! Every example scene config in `deploy/scenes/` parses and validates, and says what
//! its comment says it does.

use guvsort::mixture::Components;
use guvsort::policy::{NamedTarget, Target};
use guvsort::service::config::{SorterConfig, TransportKind, WaitMode};
use std::path::Path;

fn load(name: &str) -> SorterConfig {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("deploy/scenes")
        .join(name);
    SorterConfig::load(&p).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn every_scene_parses() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy/scenes");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "toml") {
            SorterConfig::load(&p).unwrap_or_else(|e| panic!("{e}"));
            n += 1;
        }
    }
    assert!(n >= 4, "found {n} scene configs");
}

#[test]
fn scenes_say_what_they_do() {
    let s = load("sort-stiff.toml");
    assert_eq!(s.transport.input, TransportKind::Iceoryx2);
    assert_eq!(s.transport.wait, WaitMode::Busy);
    assert!(s.transport.reports.is_empty() && !s.stages.population);
    assert_eq!(s.mixture.components, Components::Fixed(3));
    assert_eq!(s.policy.target, Target::Named(NamedTarget::Stiff));
    assert_eq!(s.policy.gates.area_um, (60.0, 225.0));
    let m = load("monitor-zenoh.toml");
    assert_eq!(m.transport.reports, vec![TransportKind::Zenoh]);
    assert_eq!(m.zenoh.listen, vec!["tcp/127.0.0.1:7447".to_string()]);
    let b = load("replay-bench.toml");
    assert!(!b.warmup.background && b.policy.deadline_us == 0);
    let k = load("kgate-zenoh.toml");
    assert!(!k.stages.mixture);
    assert_eq!(
        k.policy.target,
        Target::KRange {
            k_min: 1.0,
            k_max: 5.0
        }
    );
}

#[test]
fn config_errors_name_the_key() {
    let e = SorterConfig::from_toml("[policy]\nmin_posterier = 0.9\n", "x.toml").unwrap_err();
    assert!(e.contains("min_posterier") && e.contains("x.toml"), "{e}");
    let e = SorterConfig::from_toml("[policy]\nmin_posterior = 1.5\n", "x.toml").unwrap_err();
    assert!(e.contains("min_posterior") && e.contains("1.5"), "{e}");
    let e = SorterConfig::from_toml("[stages]\nmixture = false\n", "x.toml").unwrap_err();
    assert!(e.contains("k_min"), "{e}");
    let e = SorterConfig::from_toml("[population]\nforgetting = 0\n", "x.toml").unwrap_err();
    assert!(e.contains("population.forgetting"), "{e}");
    let e =
        SorterConfig::from_toml("[transport]\ninput = \"carrier-pigeon\"\n", "x.toml").unwrap_err();
    assert!(e.contains("carrier-pigeon") || e.contains("input"), "{e}");
}
