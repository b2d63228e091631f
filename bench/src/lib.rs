//! guvsort's measurements of itself: [`study`], the seed studies of the live mixture
//! against the batch analysis (core only: no transport, deterministic), and, with a
//! transport, the `guvsort bench` report (per-event compute, end-to-end latency
//! against the bare transport, throughput, error against run time; see the `bench`
//! module's docs, re-exported here).
//!
//! An application crate (it reports with `anyhow`); nothing but the binary, the
//! examples, the criterion bench and the tests depends on it.

#[cfg(any(feature = "iceoryx2", feature = "zenoh"))]
mod bench;
#[cfg(any(feature = "iceoryx2", feature = "zenoh"))]
pub mod gate;
pub mod study;

#[cfg(any(feature = "iceoryx2", feature = "zenoh"))]
pub use bench::*;
