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
    guvsort::io::config::load_config(&p).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn every_scene_parses() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy/scenes");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "toml") {
            guvsort::io::config::load_config(&p).unwrap_or_else(|e| panic!("{e}"));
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
    let t = load("sort-lab-tls.toml");
    assert_eq!(t.zenoh.connect, vec!["quic/192.0.2.10:7447".to_string()]);
    assert!(
        t.zenoh.listen.is_empty(),
        "behind the router nothing listens"
    );
    assert_eq!(t.zenoh.mode, guvsort::service::config::ZenohMode::Client);
    assert_eq!(t.zenoh.user.as_deref(), Some("sorter-rtdc1"));
    assert!(t.zenoh.tls_certificate.is_some() && t.zenoh.password_file.is_some());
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
    let from = |t: &str| SorterConfig::from_toml(t, "x.toml").unwrap_err();
    let e = from("[policy]\nmin_posterier = 0.9\n");
    assert_eq!(e.key(), None, "an unknown key is a parse error: {e}");
    let e = e.to_string();
    assert!(e.contains("min_posterier") && e.contains("x.toml"), "{e}");
    let e = from("[policy]\nmin_posterior = 1.5\n").to_string();
    assert!(e.contains("min_posterior") && e.contains("1.5"), "{e}");
    let e = from("[stages]\nmixture = false\n");
    assert_eq!(e.key(), Some("stages.mixture"), "{e}");
    assert!(e.to_string().contains("k_min"), "{e}");
    let e = from("[population]\nforgetting = 0\n");
    assert_eq!(e.key(), Some("population.forgetting"), "{e}");
    assert!(
        e.to_string().starts_with("x.toml: population.forgetting"),
        "{e}"
    );
    let e = from("[refit]\nnice = 20\n");
    assert_eq!(e.key(), Some("refit.nice"), "{e}");
    let e = from("[transport]\ninput = \"carrier-pigeon\"\n").to_string();
    assert!(e.contains("carrier-pigeon") || e.contains("input"), "{e}");
}

/// The example gate config parses, and its delay is the one its comment states (1 mm at
/// the Poiseuille centre-line speed of 0.04 µL/s in a 20 × 20 µm channel).
#[test]
fn the_example_gate_config_says_what_it_does() {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy/gate/gate.toml");
    let text = std::fs::read_to_string(&p).unwrap();
    let g =
        guvsort::gate::GateConfig::from_toml(&text, "gate.toml").unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(g.gate.mode, guvsort::gate::Mode::Purity);
    let (delay_us, how) = g.gate.delay().unwrap();
    assert!((delay_us - 4770.6).abs() < 2.0, "{delay_us}: {how}");
    assert!(g.gate.triggers.iceoryx2 && !g.gate.triggers.zenoh);
    let t = g.gate.timing().unwrap();
    assert_eq!(
        (t.lead_ns, t.pulse_ns, t.setup_ns),
        (50_000, 100_000, 50_000)
    );
}
