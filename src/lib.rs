//! guvsort — real-time mechanical sorting of giant unilamellar vesicles in RT-DC.
//!
//! From a vesicle's traced contour to its area expansion modulus K (the direct law of
//! Kloppe et al.), a population assignment (a Gaussian mixture on ln K) and a sort
//! decision. See `ARCHITECTURE.md` for the map and `SCIENCE` notes in each module.

pub mod analysis;
#[cfg(any(feature = "iceoryx2", feature = "zenoh"))]
pub mod bench;
pub mod cli;
#[cfg(any(feature = "iceoryx2", feature = "zenoh"))]
pub mod client;
pub mod dashboard;
pub mod features;
pub mod geometry;
pub mod io;
pub mod measurement;
pub mod mixture;
pub mod physics;
pub mod plot;
pub mod policy;
pub mod population;
pub mod record;
pub mod rng;
pub mod service;
pub mod simulate;
#[cfg(any(feature = "iceoryx2", feature = "zenoh"))]
pub mod study;
pub mod trace;
pub mod transport;
