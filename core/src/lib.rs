//! guvsort-core — the science of guvsort, with no I/O and no transport.
//!
//! From a vesicle's traced contour to its area expansion modulus K (the direct law of
//! Kloppe et al.), a population assignment (a Gaussian mixture on ln K, plain or
//! deconvolved) and a sort decision: the batch method ([`analysis`]) and the live
//! [`sorter::Sorter`]. Files, transports, the serve loop and the command line are in
//! the `guvsort` crate; the wire types in `guvsort-proto`, the only crate this one
//! depends on. See `ARCHITECTURE.md` for the map.

pub mod analysis;
pub mod features;
pub mod geometry;
pub mod measurement;
pub mod mixture;
pub mod physics;
pub mod policy;
pub mod population;
pub mod rng;
mod simd;
pub mod simulate;
pub mod sorter;
pub mod trace;
pub mod wire;
