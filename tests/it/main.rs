//! guvsort's integration tests, one module per subject, in one test binary.
//!
//! Why one binary: each integration-test binary links zenoh, iceoryx2 and HDF5, and
//! with 22 of them link time dominated CI on 2 cores (issue 12). `cargo nextest`
//! still runs every test in a process of its own, so tests that count allocations
//! ([`alloc_count`]) or open shared-memory services do not see each other.
//!
//! Modules that need a transport or the dashboard are compiled only with that
//! feature, so the feature-subset builds (`--no-default-features --features
//! iceoryx2`, …) skip them instead of failing to build.

mod alloc_count;
mod cmd;

#[cfg(any(feature = "iceoryx2", feature = "zenoh"))]
mod common;

#[cfg(unix)]
mod analyze_series;
#[cfg(feature = "iceoryx2")]
mod bench_smoke;
mod c_layout;
mod cli;
mod crate_boundaries;
#[cfg(feature = "dashboard")]
mod dashboard_browser;
mod deploy_configs;
mod fuzz_regressions;
#[cfg(any(feature = "iceoryx2", feature = "zenoh"))]
mod gate;
mod hot_path_no_alloc;
#[cfg(any(feature = "iceoryx2", feature = "zenoh"))]
mod live_drift;
#[cfg(all(feature = "iceoryx2", feature = "zenoh"))]
mod live_faults;
#[cfg(feature = "iceoryx2")]
mod live_iceoryx2;
#[cfg(feature = "iceoryx2")]
mod live_mixture;
#[cfg(feature = "zenoh")]
mod live_zenoh;
#[cfg(all(feature = "zenoh", feature = "dashboard", unix))]
mod monitor_http;
mod pixelation_circle;
mod python_analyze;
#[cfg(all(feature = "iceoryx2", feature = "zenoh"))]
mod python_e2e;
#[cfg(all(feature = "iceoryx2", feature = "zenoh"))]
mod python_from_layout;
#[cfg(all(feature = "iceoryx2", feature = "zenoh"))]
mod python_interop;
mod python_layout;
mod real_files;
#[cfg(all(feature = "iceoryx2", unix))]
mod serve_record;
#[cfg(all(feature = "iceoryx2", unix))]
mod serve_state;
mod tidy;
#[cfg(feature = "zenoh")]
mod zenoh_replay_repeat;
#[cfg(feature = "zenoh-tls")]
mod zenoh_tls;
