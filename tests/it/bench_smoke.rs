//! `guvsort bench --quick` writes its report and plots (what CI checks). No timing
//! assertions: the numbers are the machine's; only that each section and file exists.

#[test]
fn quick_bench_writes_report_and_plots() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("bench");
    let opts = guvsort::bench::BenchOptions {
        out: out.clone(),
        quick: true,
        peers: false,
        command: "tests/it/bench_smoke.rs".into(),
    };
    let s = guvsort::bench::run(&opts).unwrap();
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    for section in [
        "## Machine and run",
        "## Targets",
        "## Per-event compute",
        "## End-to-end latency",
        "## Throughput",
        "## zenoh through a router",
        "## Error against run time",
        "**Statistical floor.**",
        "## Running K over seeds",
        "## Profile",
        "nproc",
        "git rev",
    ] {
        assert!(report.contains(section), "report lacks {section:?}");
    }
    for f in [
        "latency_4000hz.svg",
        "latency_vs_rate.svg",
        "error_vs_events_dopc_deconvolved.svg",
        "error_vs_events_mixed_deconvolved.svg",
        "error_vs_events_drift_deconvolved.svg",
        "error_vs_events_mixed_plain.svg",
        "error_vs_time_mixed_deconvolved.svg",
        "error_vs_time_mixed_plain.svg",
        "compute_vs_error.svg",
    ] {
        let svg = std::fs::read_to_string(out.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
        assert!(
            svg.starts_with("<svg") && svg.ends_with("</svg>"),
            "{f} is not an SVG document"
        );
        assert!(
            report.contains(f) || f == "latency_vs_rate.svg",
            "report does not show {f}"
        );
    }
    assert!(out.join("report.json").is_file());
    // Every replay ran and got decisions back (losses are load-dependent: reported, not asserted).
    let router = s.zenoh_router.as_ref().expect("the router comparison ran");
    assert!(
        router
            .rows
            .iter()
            .any(|r| r.run.transport == guvsort::bench::Tp::ZenohLab),
        "the lab router (mutual TLS) row is there"
    );
    for r in s
        .e2e
        .iter()
        .chain(&s.throughput)
        .chain(router.rows.iter().map(|r| &r.run))
    {
        assert!(
            r.sent > 0 && r.decisions > 0,
            "{:?} {:?} {}",
            r.transport,
            r.side,
            r.rate
        );
    }
    assert!(s.compute.events > 0 && !s.error.is_empty());
    // The gate section: each live row also carries the same run's end-to-end latency.
    let g = s.gate.as_ref().expect("gate section");
    assert!(report.contains("## Gate: purity, yield, timing"));
    for j in &g.jitter {
        assert!(j.e2e_sent > 0 && j.e2e_decisions > 0, "{j:?}");
        assert!(j.e2e_us[0] > 0.0 && j.e2e_us[0] <= j.e2e_us[3], "{j:?}");
    }
    // Both mixture models in the error section, each with its bootstrap floor drawn.
    for model in ["deconvolved", "plain"] {
        assert!(s.error.iter().any(|c| c.model == model && c.default));
        assert!(s
            .error_floor
            .iter()
            .any(|f| f.model == model && f.points.iter().any(|p| p.floor.is_some())));
    }
    let svg = std::fs::read_to_string(out.join("error_vs_events_mixed_deconvolved.svg")).unwrap();
    assert!(svg.contains("bootstrap SE"), "the floor is drawn");
    // The seed section: every run accounted for, both models summarised.
    let seeds = s.seeds.as_ref().expect("seed section");
    for model in ["deconvolved", "plain"] {
        assert!(seeds.summaries.iter().any(|x| x.model == model));
    }
    for r in &seeds.runs {
        assert_eq!(r.events_in, r.decisions + r.drops, "{r:?}");
        assert!(!r.nan_seen, "{r:?}");
    }
}
