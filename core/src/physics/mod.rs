//! The physics between a measured shape and the membrane's area expansion modulus K:
//! pixelation correction of D, the viscosity of the medium, and the two K laws of the
//! paper. Pure functions, no I/O, no allocation.
//!
//! Units used throughout (SCIENCE §5): area A in µm², channel width L in µm, flow rate
//! Q in µL/s (= mm³/s), viscosity η in mPa·s at the API, K in N/m. The dimensionless
//! modulus K̂ = K·L²/(η·Q) is taken with L in mm, Q in mm³/s, η in Pa·s: plain SI would
//! be off by 10³ in K̂ and make the published coefficients meaningless.

pub mod laws;
pub mod pixelation;
pub mod resolution;
pub mod viscosity;

pub use laws::{CollectiveLaw, DirectK, DirectLaw, LawFlags};
pub use pixelation::pixelation_offset;
pub use viscosity::{viscosity_mpa_s, Medium, ViscosityError};
