//! The live service: the [`Sorter`] of `guvsort-core` (decisions, learning, refit,
//! config and state, re-exported here), the [`serve`] loop that runs it between
//! transports with its taps (recording, state file, [`dashboard`]), and the [`client`]
//! ends of the sort path (replayer, gate, report and status subscribers).
//!
//! Builds on core, io and transport; never on the command line (the binary) or the
//! bench (checked by `tests/it/crate_boundaries.rs`).

pub use guvsort_core::sorter::*;

#[cfg(any(feature = "iceoryx2", feature = "zenoh"))]
pub mod client;
pub mod dashboard;
pub mod gate;
#[cfg(any(feature = "iceoryx2", feature = "zenoh"))]
pub mod harness;
mod idle;
pub mod realtime;
#[cfg(any(feature = "iceoryx2", feature = "zenoh"))]
pub mod serve;
