//! The service: the live [`Sorter`] of `guvsort-core` (decisions, learning, refit,
//! config and state, re-exported here) and the [`serve`] loop that runs it between
//! transports, with its taps (recording, state file, dashboard).

pub use guvsort_core::sorter::*;

#[cfg(any(feature = "iceoryx2", feature = "zenoh"))]
pub mod serve;
