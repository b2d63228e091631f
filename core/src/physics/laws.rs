//! The paper's two laws from deformation to the area expansion modulus K
//! (Kloppe et al., "High-Throughput Mechanical Characterization of Giant Unilamellar
//! Vesicles by Real-Time Deformability Cytometry", Eqs. K-func-final and k-slope).
//!
//! Dimensionless numbers: Â = A/L² and K̂ = K·L²/(η·Q) with **L in mm, Q in µL/s
//! (mm³/s), η in Pa·s, K in N/m** — in SI, K̂ = 1e-3·K·L²/(η·Q). With plain SI the
//! published coefficients are off by 10³ (SCIENCE §5).
//!
//! **Direct law** (one vesicle; γ = 3.40e-4, β = 2.16):
//! `K̂ = γ · D^(−β·√Â) / Â`, evaluated in log space:
//! `ln K = ln γ − β·√Â·ln D − ln Â + ln(η·Q/L²)`.
//!
//! **Collective law** (a population; a = 0.0015, b = 1.75): fit D = s·A + c, then
//! `K̂ = a·(s·L²)^(−b)` with s in 1/µm² and L in µm (s·L² is dimensionless).
//!
//! Stated validity: D in (0, 0.06], Â in [0.12, 0.56]. Outside, the value is still
//! given and [`LawFlags::OUTSIDE_LAW_RANGE`] is set.
//!
//! **Censoring.** A corrected D below the resolution floor `d_floor` (default
//! [`DirectLaw::DEFAULT_D_FLOOR`] = 1e-4, about a tenth of the scatter of D on a
//! 0.34 µm grid) — including D ≤ 0 — cannot be resolved: the vesicle is too stiff.
//! K is then evaluated at D = `d_floor`, which is a *lower bound* on K (K falls with
//! D), and [`LawFlags::STIFF_CENSORED`] is set. ln K is therefore finite for every
//! finite input.

use serde::{Deserialize, Serialize};

/// Flags on a K value. A bit set, stable on the wire (`SortDecision.flags`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash, Serialize, Deserialize)]
pub struct LawFlags(pub u32);

impl LawFlags {
    /// D or Â outside the law's stated validity (D in (0, 0.06], Â in [0.12, 0.56]).
    pub const OUTSIDE_LAW_RANGE: LawFlags = LawFlags(1 << 0);
    /// D below the resolution floor: K is a lower bound.
    pub const STIFF_CENSORED: LawFlags = LawFlags(1 << 1);

    pub const fn empty() -> Self {
        LawFlags(0)
    }
    pub const fn contains(self, other: LawFlags) -> bool {
        self.0 & other.0 == other.0 && other.0 != 0
    }
    pub fn insert(&mut self, other: LawFlags) {
        self.0 |= other.0;
    }
    pub const fn union(self, other: LawFlags) -> Self {
        LawFlags(self.0 | other.0)
    }
    /// Names of the set flags, for TSV and JSON output.
    pub fn names(self) -> impl Iterator<Item = &'static str> {
        [
            (Self::OUTSIDE_LAW_RANGE, "outside_law_range"),
            (Self::STIFF_CENSORED, "stiff_censored"),
        ]
        .into_iter()
        .filter(move |(f, _)| self.contains(*f))
        .map(|(_, n)| n)
    }
    /// The set flags joined by `,`, or `-` when none.
    pub fn to_list(self) -> String {
        let v: Vec<&str> = self.names().collect();
        if v.is_empty() {
            "-".into()
        } else {
            v.join(",")
        }
    }
}

/// Stated validity of both laws.
pub const D_RANGE: (f64, f64) = (0.0, 0.06);
/// Stated validity of Â = A/L².
pub const A_HAT_RANGE: (f64, f64) = (0.12, 0.56);

/// `ln(η·Q/L²)` in the K̂ convention: η in mPa·s → Pa·s, L in µm → mm. K = K̂·exp(this).
pub fn ln_scale(viscosity_mpa_s: f64, flow_rate_ul_s: f64, channel_width_um: f64) -> f64 {
    (viscosity_mpa_s * 1e-3).ln() + flow_rate_ul_s.ln() - 2.0 * (channel_width_um * 1e-3).ln()
}

/// Whether D and Â are inside the laws' stated validity.
pub fn in_law_range(deform: f64, a_hat: f64) -> bool {
    deform > D_RANGE.0 && deform <= D_RANGE.1 && a_hat >= A_HAT_RANGE.0 && a_hat <= A_HAT_RANGE.1
}

/// The direct law with its coefficients and censoring floor.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DirectLaw {
    pub gamma: f64,
    pub beta: f64,
    /// Resolution floor of the corrected D; below it the event is censored.
    pub d_floor: f64,
}

impl Default for DirectLaw {
    fn default() -> Self {
        DirectLaw {
            gamma: 3.40e-4,
            beta: 2.16,
            d_floor: Self::DEFAULT_D_FLOOR,
        }
    }
}

/// The direct law's answer for one event.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DirectK {
    /// ln K (K in N/m). Finite for every finite input.
    pub ln_k: f64,
    pub flags: LawFlags,
}

impl DirectK {
    /// K in N/m (a lower bound when censored). Finite: ln K is clamped to ±700.
    pub fn k(&self) -> f64 {
        self.ln_k.clamp(-700.0, 700.0).exp()
    }
    pub fn censored(&self) -> bool {
        self.flags.contains(LawFlags::STIFF_CENSORED)
    }
}

impl DirectLaw {
    /// Default resolution floor of the corrected deformation.
    pub const DEFAULT_D_FLOOR: f64 = 1e-4;

    /// ln K̂ of one vesicle of corrected deformation `deform` and relative area `a_hat`.
    /// Requires `deform > 0` and `a_hat > 0`; see [`DirectLaw::ln_k`] for the guarded
    /// version.
    pub fn ln_k_hat(&self, deform: f64, a_hat: f64) -> f64 {
        self.gamma.ln() - self.beta * a_hat.sqrt() * deform.ln() - a_hat.ln()
    }

    /// ln K (N/m) of one event: corrected D, area A (µm²), channel width L (µm),
    /// viscosity η (mPa·s), flow rate Q (µL/s). `ln_scale` is [`ln_scale`] of the
    /// measurement, computed once per measurement.
    ///
    /// D below `d_floor` (and D ≤ 0, NaN) is censored at the floor. A non-positive or
    /// non-finite area is the caller's to reject (features never produce one); here it
    /// is clamped to a tiny positive Â so that the result stays finite.
    pub fn ln_k(&self, deform: f64, area_um: f64, channel_width_um: f64, ln_scale: f64) -> DirectK {
        let mut flags = LawFlags::empty();
        let a_hat = {
            let a = area_um / (channel_width_um * channel_width_um);
            if a.is_finite() && a > 0.0 {
                a.clamp(1e-12, 1e12)
            } else {
                1e-12
            }
        };
        let floor = if self.d_floor.is_finite() && self.d_floor > 0.0 {
            self.d_floor
        } else {
            Self::DEFAULT_D_FLOOR
        };
        let d = if deform.is_finite() && deform >= floor {
            deform
        } else {
            flags.insert(LawFlags::STIFF_CENSORED);
            floor
        };
        if !in_law_range(deform, a_hat) {
            flags.insert(LawFlags::OUTSIDE_LAW_RANGE);
        }
        let ln_k =
            self.ln_k_hat(d.min(1.0), a_hat) + if ln_scale.is_finite() { ln_scale } else { 0.0 };
        DirectK {
            ln_k: ln_k.clamp(-1e6, 1e6),
            flags,
        }
    }

    /// Inverse of the direct law: the D a vesicle of modulus `k` (N/m) and area
    /// `area_um` shows. Used to build synthetic measurements (SCIENCE §8):
    /// `D = (γ/(K̂·Â))^(1/(β·√Â))`.
    pub fn deform_for(&self, k: f64, area_um: f64, channel_width_um: f64, ln_scale: f64) -> f64 {
        let a_hat = area_um / (channel_width_um * channel_width_um);
        let ln_k_hat = k.ln() - ln_scale;
        ((self.gamma.ln() - ln_k_hat - a_hat.ln()) / (self.beta * a_hat.sqrt())).exp()
    }
}

/// The collective law with its coefficients.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CollectiveLaw {
    pub a: f64,
    pub b: f64,
}

impl Default for CollectiveLaw {
    fn default() -> Self {
        CollectiveLaw { a: 0.0015, b: 1.75 }
    }
}

impl CollectiveLaw {
    /// ln K (N/m) from the slope `s` (1/µm²) of D = s·A + c. `None` when the slope is
    /// not positive (no stiffness can be read from a flat or falling D(A)).
    pub fn ln_k(&self, slope_per_um2: f64, channel_width_um: f64, ln_scale: f64) -> Option<f64> {
        let x = slope_per_um2 * channel_width_um * channel_width_um;
        if !(x.is_finite() && x > 0.0) {
            return None;
        }
        Some(self.a.ln() - self.b * x.ln() + ln_scale)
    }

    /// Inverse: the slope s (1/µm²) a population of modulus `k` shows.
    pub fn slope_for(&self, k: f64, channel_width_um: f64, ln_scale: f64) -> f64 {
        let ln_k_hat = k.ln() - ln_scale;
        ((self.a.ln() - ln_k_hat) / self.b).exp() / (channel_width_um * channel_width_um)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// SCIENCE §5 example: A = 100 µm², L = 20 µm, η = 6.3 mPa·s, Q = 0.04 µL/s,
    /// D = 0.0069 → K ≈ 0.185 N/m.
    #[test]
    fn science_md_direct_example() {
        let s = ln_scale(6.3, 0.04, 20.0);
        let k = DirectLaw::default().ln_k(0.0069, 100.0, 20.0, s);
        assert!((k.k() - 0.185).abs() < 0.0005, "K = {}", k.k());
        assert_eq!(k.flags, LawFlags::empty());
        // The same number from the SI form K = γ·η·Q / (1e-3 · A · D^(β·√Â)).
        let si = 3.40e-4 * 6.3e-3 * 0.04e-9 / (1e-3 * 100e-12 * 0.0069f64.powf(2.16 * 0.5));
        assert!((k.k() / si - 1.0).abs() < 1e-12, "{} vs {si}", k.k());
    }

    /// The paper's capillary-number check (SCIENCE §5): Ca = η·γ̇·r/K with γ̇ ≈ 35000/s
    /// lands within 20 % of D for K = 0.1 N/m (η' = 15 mPa·s, Q' 0.04, L' 20 µm).
    #[test]
    fn capillary_number_agreement() {
        let law = DirectLaw::default();
        let s = ln_scale(15.0, 0.04, 20.0);
        let area = 100.0;
        let r = (area / std::f64::consts::PI).sqrt() * 1e-6;
        let d = law.deform_for(0.1, area, 20.0, s);
        let ca = 15e-3 * 35000.0 * r / 0.1;
        assert!((d / ca - 1.0).abs() < 0.2, "D = {d}, Ca = {ca}");
    }

    /// DOPC: K = 0.186 N/m gives s·L² ≈ 0.049 from the collective law, 0.046 from the
    /// direct law's D(A) (SCIENCE §5). Here: the collective inverse, and the round trip.
    #[test]
    fn collective_dopc_slope() {
        let law = CollectiveLaw::default();
        let sc = ln_scale(6.3, 0.04, 20.0);
        let s = law.slope_for(0.186, 20.0, sc);
        assert!((s * 400.0 - 0.049).abs() < 0.001, "s·L² = {}", s * 400.0);
        let back = law.ln_k(s, 20.0, sc).unwrap().exp();
        assert!((back - 0.186).abs() < 1e-12);
        assert_eq!(law.ln_k(0.0, 20.0, sc), None);
        assert_eq!(law.ln_k(-1e-4, 20.0, sc), None);
        // The direct law's D(A) over A in [60, 225] has slope ≈ 0.046 in s·L² units.
        let dl = DirectLaw::default();
        let (a0, a1) = (60.0, 225.0);
        let slope =
            (dl.deform_for(0.186, a1, 20.0, sc) - dl.deform_for(0.186, a0, 20.0, sc)) / (a1 - a0);
        assert!(
            (slope * 400.0 - 0.046).abs() < 0.004,
            "direct slope·L² = {}",
            slope * 400.0
        );
    }

    #[test]
    fn censoring_and_range_flags() {
        let law = DirectLaw::default();
        let s = ln_scale(4.7, 0.08, 20.0);
        let at_floor = law.ln_k(law.d_floor, 100.0, 20.0, s);
        for d in [0.0, -0.003, 1e-12, f64::NAN] {
            let k = law.ln_k(d, 100.0, 20.0, s);
            assert!(k.censored(), "D = {d}");
            assert!(k.ln_k.is_finite());
            assert_eq!(k.ln_k, at_floor.ln_k, "censored at the floor");
        }
        assert!(!at_floor.censored());
        assert!(law
            .ln_k(0.07, 100.0, 20.0, s)
            .flags
            .contains(LawFlags::OUTSIDE_LAW_RANGE));
        assert!(law
            .ln_k(0.01, 30.0, 20.0, s)
            .flags
            .contains(LawFlags::OUTSIDE_LAW_RANGE));
        assert!(!law
            .ln_k(0.01, 100.0, 20.0, s)
            .flags
            .contains(LawFlags::OUTSIDE_LAW_RANGE));
        // A lower bound: any resolvable D above the floor gives a smaller K.
        assert!(law.ln_k(2e-4, 100.0, 20.0, s).ln_k < at_floor.ln_k);
        assert_eq!(
            LawFlags::STIFF_CENSORED
                .union(LawFlags::OUTSIDE_LAW_RANGE)
                .to_list(),
            "outside_law_range,stiff_censored"
        );
        assert_eq!(LawFlags::empty().to_list(), "-");
    }

    proptest! {
        /// Round trip: D from K by the inverse law, back to K, for any K and Â in range.
        #[test]
        fn inverse_round_trip(ln_k in -4.0f64..2.0, area in 40.0f64..250.0) {
            let law = DirectLaw { d_floor: 1e-300, ..DirectLaw::default() };
            let s = ln_scale(6.3, 0.04, 20.0);
            let d = law.deform_for(ln_k.exp(), area, 20.0, s);
            let back = law.ln_k(d, area, 20.0, s);
            prop_assert!((back.ln_k - ln_k).abs() < 1e-9);
        }

        /// SCIENCE/issue sweep: D from 1e-12 to 0.2 (and ≤ 0), A from 1 to 1e4 µm², η, Q, L
        /// over wide ranges: ln K and K finite everywhere.
        #[test]
        fn no_nan_or_inf_anywhere(
            log_d in -12.0f64..(0.2f64).log10(), neg in prop::bool::ANY,
            log_a in 0.0f64..4.0, eta in 0.5f64..100.0, q in 0.001f64..1.0, l in 5.0f64..100.0,
            floor in prop::option::of(1e-8f64..1e-2),
        ) {
            let law = DirectLaw { d_floor: floor.unwrap_or(DirectLaw::DEFAULT_D_FLOOR), ..DirectLaw::default() };
            let d = if neg { -(10f64.powf(log_d)) } else { 10f64.powf(log_d) };
            let s = ln_scale(eta, q, l);
            prop_assert!(s.is_finite());
            let k = law.ln_k(d, 10f64.powf(log_a), l, s);
            prop_assert!(k.ln_k.is_finite());
            prop_assert!(k.k().is_finite() && k.k() > 0.0);
            if neg { prop_assert!(k.censored()); }
            let c = CollectiveLaw::default().ln_k(10f64.powf(log_d) / 100.0, l, s);
            prop_assert!(c.is_none_or(f64::is_finite));
        }
    }
}
