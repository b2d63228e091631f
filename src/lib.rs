//! guvsort — real-time mechanical sorting of giant unilamellar vesicles in RT-DC.
//!
//! From a vesicle's traced contour to its area expansion modulus K (the direct law of
//! Kloppe et al.), a population assignment (a Gaussian mixture on ln K) and a sort
//! decision. The science is the crate `guvsort-core` (re-exported here under its
//! module names); this crate adds files, transports, the serve loop, the dashboard,
//! the clients and the command line. See `ARCHITECTURE.md` for the map.

pub use guvsort_bench as bench;
pub use guvsort_bench::study;
pub use guvsort_core::{
    analysis, features, geometry, measurement, mixture, physics, policy, population, rng, trace,
    wire,
};
pub use guvsort_io as io;
pub use guvsort_io::{plot, record, simulate};
pub use guvsort_service as service;
#[cfg(any(feature = "iceoryx2", feature = "zenoh"))]
pub use guvsort_service::client;
pub use guvsort_service::dashboard;
pub use guvsort_service::{gate, realtime};
pub use guvsort_transport as transport;

pub mod options;
