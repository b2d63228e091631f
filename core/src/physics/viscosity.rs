//! Viscosity of the measurement medium.
//!
//! Methyl-cellulose PBS (Büyükurgancı et al. 2022, doi:10.1016/j.bpj.2022.09.028):
//! a shear-thinning power-law fluid. With T in °C, Q in µL/s (= mm³/s), L in mm:
//!
//! ```text
//! Tk = T + 273.15
//! k  = a·exp(3379.7 / Tk)          n = 0.00223·Tk + b
//! shear = 8·Q / L³ · (0.6671 + 0.2121/n)
//! η [mPa·s] = 1000 · k · shear^(n − 1)
//! 0.49 % (CellCarrier):  a = 2.30e-6,  b = −0.0056
//! 0.59 % (CellCarrierB): a = 5.70e-6,  b = −0.0744
//! 0.83 %:                a = 16.52e-6, b = −0.1455
//! ```
//! valid 22–37 °C. Water: Kestin et al. 1978 (J. Phys. Chem. Ref. Data 7, 941),
//! η(T) = 1.002 mPa·s · 10^{(20−T)(1.2378 − 1.303e−3(20−T) + 3.06e−6(20−T)² + 2.55e−8(20−T)³)/(96+T)},
//! valid 0–40 °C.

use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// The medium the vesicles are measured in.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Medium {
    /// 0.49 % methyl cellulose in PBS ("CellCarrier").
    CellCarrier,
    /// 0.59 % methyl cellulose in PBS ("CellCarrierB").
    CellCarrierB,
    /// 0.83 % methyl cellulose in PBS.
    Mc083,
    /// Water (Newtonian).
    Water,
}

impl Medium {
    /// Power-law coefficients (a, b) of the MC-PBS model; `None` for water.
    fn mc_coefficients(self) -> Option<(f64, f64)> {
        match self {
            Medium::CellCarrier => Some((2.30e-6, -0.0056)),
            Medium::CellCarrierB => Some((5.70e-6, -0.0744)),
            Medium::Mc083 => Some((16.52e-6, -0.1455)),
            Medium::Water => None,
        }
    }

    /// Temperature range (°C) over which the model was fitted.
    pub fn valid_temperature(self) -> (f64, f64) {
        match self {
            Medium::Water => (0.0, 40.0),
            _ => (22.0, 37.0),
        }
    }

    /// Whether `temperature_c` lies outside [`valid_temperature`](Self::valid_temperature),
    /// so that a viscosity there is an extrapolation.
    pub fn extrapolates(self, temperature_c: f64) -> bool {
        let (lo, hi) = self.valid_temperature();
        !(lo..=hi).contains(&temperature_c)
    }

    /// The names accepted on the command line and in `.rtdc` files.
    pub const NAMES: &'static str =
        "CellCarrier (0.49 % MC-PBS), CellCarrierB (0.59 %), 0.83% (or mc0.83), water";
}

impl fmt::Display for Medium {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Medium::CellCarrier => "CellCarrier",
            Medium::CellCarrierB => "CellCarrierB",
            Medium::Mc083 => "0.83%",
            Medium::Water => "water",
        })
    }
}

impl FromStr for Medium {
    type Err = ViscosityError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let k: String = s
            .trim()
            .to_ascii_lowercase()
            .chars()
            .filter(|c| !c.is_whitespace() && *c != '-' && *c != '_')
            .collect();
        Ok(match k.as_str() {
            "cellcarrier" | "0.49%" | "0.49" | "mc0.49" | "0.49%mcpbs" => Medium::CellCarrier,
            "cellcarrierb" | "0.59%" | "0.59" | "mc0.59" | "0.59%mcpbs" => Medium::CellCarrierB,
            "0.83%" | "0.83" | "mc0.83" | "0.83%mcpbs" => Medium::Mc083,
            "water" | "h2o" => Medium::Water,
            _ => return Err(ViscosityError::UnknownMedium(s.to_string())),
        })
    }
}

/// Why no viscosity could be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ViscosityError {
    #[error("unknown medium {0:?}; known: {names} (or give the viscosity with --viscosity)", names = Medium::NAMES)]
    UnknownMedium(String),
    #[error("{what} = {value} is not a positive finite number")]
    NotPositive { what: &'static str, value: f64 },
    #[error("temperature {0} °C is not a finite number")]
    BadTemperature(f64),
    #[error(
        "temperature {0} °C is outside {lo}–{hi} °C, where an aqueous medium is liquid and \
         its viscosity model means anything",
        lo = LIQUID_C.0,
        hi = LIQUID_C.1
    )]
    NotLiquid(f64),
    #[error(
        "temperature {0} °C is where the extrapolated MC-PBS model stops thinning as the \
         medium warms (at this flow rate and channel width): no value there"
    )]
    NotThinning(f64),
    #[error(
        "the MC-PBS model gives {value:.3} mPa·s at this flow rate and channel width, less \
         than water's {water:.3} mPa·s at the same temperature: a shear rate of {shear:.2e} /s, \
         far beyond the model's (check the units: µL/s, µm)"
    )]
    ThinnerThanWater { value: f64, water: f64, shear: f64 },
}

/// Temperatures (°C) at which the media are liquid at ambient pressure, the widest
/// range [`viscosity_mpa_s`] extrapolates to. Beyond it the MC-PBS power law runs away
/// (its flow index passes 1 near 175 °C: 596 mPa·s for CellCarrierB at 500 °C, against
/// 4.8 at 22 °C), and a value there is a typo (240 for 24.0) or a missing sensor's code.
/// Inside it, an MC-PBS medium's extrapolation beyond its fitted 22–37 °C is also
/// refused where it stops thinning with temperature ([`ViscosityError::NotThinning`]:
/// from about 70 °C at 0.32 µL/s and 93 °C at 0.08 in a 20 µm channel; the turning
/// point falls with the shear rate, to 38 °C at 0.32 µL/s in 8 µm, and about where it
/// falls into the fitted range the model's value falls below water's, which is refused
/// too: [`ViscosityError::ThinnerThanWater`]).
pub const LIQUID_C: (f64, f64) = (0.0, 100.0);

fn positive(what: &'static str, value: f64) -> Result<f64, ViscosityError> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(ViscosityError::NotPositive { what, value })
    }
}

/// Viscosity in mPa·s of `medium` at `temperature_c` in a channel of width
/// `channel_width_um` (µm) at total flow rate `flow_rate_ul_s` (µL/s).
///
/// Outside the model's temperature range the value is extrapolated; callers flag it
/// with [`Medium::valid_temperature`]. Outside [`LIQUID_C`] there is no value, nor
/// where an MC-PBS medium's power law, extrapolated beyond its fitted temperatures,
/// would get thicker as it warms:
/// d ln η / dT = −3379.7/T² + 0.00223·(ln γ̇ + (n − 1)·d ln γ̇/dn) ≥ 0, with T in K,
/// n = 0.00223·T + b and γ̇ = 8Q/L³·(0.6671 + 0.2121/n).
///
/// An MC-PBS medium is never thinner than its solvent: a value below water's at the
/// same temperature ([`ViscosityError::ThinnerThanWater`]) means a shear rate beyond
/// the power law's, about 4·10⁶ /s and more. A unit slip gets there by far (80 µL/s
/// for 0.08 through 20 µm: 8·10⁷ /s); RT-DC's channels of 10–40 µm at up to
/// 0.32 µL/s stay above the floor (closest: 0.83 % through 10 µm at 0.32 µL/s and
/// 22 °C, 1.13 against 0.955 mPa·s).
///
/// # Errors
/// A non-finite temperature, one outside [`LIQUID_C`] or where the model stops
/// thinning, a non-positive flow rate or channel width, or a value below water's.
pub fn viscosity_mpa_s(
    medium: Medium,
    temperature_c: f64,
    flow_rate_ul_s: f64,
    channel_width_um: f64,
) -> Result<f64, ViscosityError> {
    if !temperature_c.is_finite() {
        return Err(ViscosityError::BadTemperature(temperature_c));
    }
    if !(LIQUID_C.0..=LIQUID_C.1).contains(&temperature_c) {
        return Err(ViscosityError::NotLiquid(temperature_c));
    }
    match medium.mc_coefficients() {
        None => Ok(water_mpa_s(temperature_c)),
        Some((a, b)) => {
            let q = positive("flow rate (µL/s)", flow_rate_ul_s)?;
            let l_mm = positive("channel width (µm)", channel_width_um)? * 1e-3;
            let tk = temperature_c + 273.15;
            let k = a * (3379.7 / tk).exp();
            let n = 0.00223 * tk + b;
            let shear = 8.0 * q / (l_mm * l_mm * l_mm) * (0.6671 + 0.2121 / n);
            // Only where the law is extrapolated in temperature: inside its fitted range
            // it is used as fitted, down to water's viscosity (below).
            if medium.extrapolates(temperature_c) {
                let dln_shear_dn = -0.2121 / (n * n) / (0.6671 + 0.2121 / n);
                let slope = -3379.7 / (tk * tk) + 0.00223 * (shear.ln() + (n - 1.0) * dln_shear_dn);
                if !(slope < 0.0) {
                    return Err(ViscosityError::NotThinning(temperature_c));
                }
            }
            let value = 1000.0 * k * shear.powf(n - 1.0);
            let water = water_mpa_s(temperature_c);
            if !(value >= water) {
                return Err(ViscosityError::ThinnerThanWater {
                    value,
                    water,
                    shear,
                });
            }
            Ok(value)
        }
    }
}

/// Water's viscosity at `temperature_c` (Kestin et al. 1978), mPa·s.
fn water_mpa_s(temperature_c: f64) -> f64 {
    let d = 20.0 - temperature_c;
    let e = d * (1.2378 - 1.303e-3 * d + 3.06e-6 * d * d + 2.55e-8 * d * d * d)
        / (96.0 + temperature_c);
    1.002 * 10f64.powf(e)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// SCIENCE §4: 0.59 %, L = 20 µm, 23.7 °C → 6.273 mPa·s at Q 0.04, 4.713 at Q 0.08
    /// (the paper quotes 6.3 and 4.7).
    #[test]
    fn science_md_values() {
        let a = viscosity_mpa_s(Medium::CellCarrierB, 23.7, 0.04, 20.0).unwrap();
        let b = viscosity_mpa_s(Medium::CellCarrierB, 23.7, 0.08, 20.0).unwrap();
        assert!((a - 6.273).abs() < 5e-4, "{a}");
        assert!((b - 4.713).abs() < 5e-4, "{b}");
    }

    /// Water: 1.002 mPa·s at 20 °C by construction; 0.890 at 25 °C (CRC handbook 0.8900).
    /// An MC-PBS value below water's is refused, naming both and the shear rate: a
    /// flow rate or channel width off by a factor of 1000 (µL/s read as nL/s, mm as
    /// µm). Over every medium, 22–37 °C, 0.004–0.32 µL/s and 10–40 µm channels (RT-DC's
    /// range and beyond: 0.32 µL/s through 10 µm is 3.2 m/s) the model stays above
    /// water and gives a value; the closest is 1.13 against 0.955 mPa·s.
    #[test]
    fn never_thinner_than_water() {
        let e = viscosity_mpa_s(Medium::CellCarrierB, 23.7, 80.0, 20.0).unwrap_err();
        let ViscosityError::ThinnerThanWater {
            value,
            water,
            shear,
        } = e
        else {
            panic!("{e:?}")
        };
        // Water at 23.7 °C: 0.917 mPa·s (CRC: 0.890 at 25, 0.932 at 23).
        assert!(
            value < water && (water - 0.917).abs() < 0.001,
            "{value} {water}"
        );
        // 8·80/0.02³·(0.6671 + 0.2121/n), n = 0.00223·296.85 − 0.0744 = 0.5876.
        let n = 0.00223 * 296.85 - 0.0744;
        assert!((shear / (8.0 * 80.0 / 8e-6 * (0.6671 + 0.2121 / n)) - 1.0).abs() < 1e-12);
        assert!(
            e.to_string().contains("less than water's 0.917 mPa·s"),
            "{e}"
        );
        assert!(matches!(
            viscosity_mpa_s(Medium::CellCarrier, 23.7, 0.08, 0.02),
            Err(ViscosityError::ThinnerThanWater { .. })
        ));
        for medium in [Medium::CellCarrier, Medium::CellCarrierB, Medium::Mc083] {
            for t in [22.0, 24.0, 30.0, 37.0] {
                for q in [0.004, 0.01, 0.04, 0.08, 0.16, 0.32] {
                    for l in [10.0, 15.0, 20.0, 30.0, 40.0] {
                        let v = viscosity_mpa_s(medium, t, q, l).unwrap();
                        assert!(v > water_mpa_s(t), "{medium} {t} °C {q} µL/s {l} µm: {v}");
                    }
                }
            }
        }
    }

    #[test]
    fn water() {
        assert!((viscosity_mpa_s(Medium::Water, 20.0, 0.04, 20.0).unwrap() - 1.002).abs() < 1e-12);
        assert!((viscosity_mpa_s(Medium::Water, 25.0, 0.04, 20.0).unwrap() - 0.8900).abs() < 1e-3);
        assert!((viscosity_mpa_s(Medium::Water, 37.0, 0.04, 20.0).unwrap() - 0.6913).abs() < 2e-3);
    }

    /// Shear thinning: more MC, more viscous; faster flow, less viscous; warmer, less viscous.
    #[test]
    fn orderings() {
        let v = |m, t, q| viscosity_mpa_s(m, t, q, 20.0).unwrap();
        assert!(v(Medium::CellCarrier, 24.0, 0.04) < v(Medium::CellCarrierB, 24.0, 0.04));
        assert!(v(Medium::CellCarrierB, 24.0, 0.04) < v(Medium::Mc083, 24.0, 0.04));
        assert!(v(Medium::CellCarrierB, 24.0, 0.16) < v(Medium::CellCarrierB, 24.0, 0.04));
        assert!(v(Medium::CellCarrierB, 30.0, 0.04) < v(Medium::CellCarrierB, 24.0, 0.04));
    }

    /// In a 20 µm channel at 0.02–0.32 µL/s every value the model gives gets smaller as
    /// the medium warms (checked by finite differences, independent of the analytic
    /// slope the function refuses by); a refusal inside the liquid range is the model's
    /// turning point and lasts to its end; nothing beyond the liquid range has a value.
    #[test]
    fn only_values_that_thin_with_temperature() {
        for m in [
            Medium::CellCarrier,
            Medium::CellCarrierB,
            Medium::Mc083,
            Medium::Water,
        ] {
            for q in [0.02, 0.04, 0.08, 0.16, 0.32] {
                let v = |t| viscosity_mpa_s(m, t, q, 20.0);
                let mut last = f64::INFINITY;
                let mut refused_from = None;
                for k in 0..=1000 {
                    let t = LIQUID_C.0 + (LIQUID_C.1 - LIQUID_C.0) * k as f64 / 1000.0;
                    match (v(t), refused_from) {
                        (Ok(eta), None) => {
                            assert!(eta > 0.0 && eta < last, "{m} {q}: {eta} at {t} °C");
                            assert!(
                                v(t + 1e-3).is_ok_and(|e| e < eta) || v(t + 1e-3).is_err(),
                                "{m} {q} {t}"
                            );
                            last = eta;
                        }
                        (Err(e), _) => {
                            assert_eq!(e, ViscosityError::NotThinning(t), "{m} {q}");
                            refused_from.get_or_insert(t);
                        }
                        (Ok(eta), Some(t0)) => {
                            panic!("{m} {q}: {eta} at {t} after a refusal at {t0}")
                        }
                    }
                }
                // The turning point is far above any instrument's 22–37 °C.
                assert!(
                    refused_from.is_none_or(|t0| t0 > 65.0),
                    "{m} {q}: {refused_from:?}"
                );
                if m == Medium::Water {
                    assert_eq!(refused_from, None);
                }
                for t in [-0.5, 100.5, 240.0, -273.15] {
                    let e = v(t).unwrap_err();
                    assert_eq!(e, ViscosityError::NotLiquid(t), "{m} at {t}");
                    assert!(e.to_string().contains(&t.to_string()), "{e}");
                }
            }
        }
        // At a shear rate far beyond the fit's (0.32 µL/s through 8 µm, 5 m/s) the turning
        // point is 38.2 °C: the fitted 22–37 °C still give their values where they are
        // above water's, the extrapolation above the turning point does not, and at 22 °C
        // the model is below water's 0.955 mPa·s (0.862) and refused as that.
        let v = |t| viscosity_mpa_s(Medium::CellCarrierB, t, 0.32, 8.0);
        assert!(v(30.0).is_ok() && v(37.0).is_ok());
        assert_eq!(v(39.0), Err(ViscosityError::NotThinning(39.0)));
        assert!(matches!(
            v(22.0),
            Err(ViscosityError::ThinnerThanWater { .. })
        ));
        // The turning point of 0.59 % at 0.08 µL/s, by the slope: between 92 and 93 °C.
        assert!(viscosity_mpa_s(Medium::CellCarrierB, 92.0, 0.08, 20.0).is_ok());
        assert!(viscosity_mpa_s(Medium::CellCarrierB, 93.0, 0.08, 20.0).is_err());
    }

    #[test]
    fn errors_name_the_value() {
        let e = viscosity_mpa_s(Medium::CellCarrier, 24.0, -1.0, 20.0).unwrap_err();
        assert!(e.to_string().contains("flow rate"));
        assert!(viscosity_mpa_s(Medium::CellCarrier, f64::NAN, 0.04, 20.0).is_err());
        assert!("honey"
            .parse::<Medium>()
            .unwrap_err()
            .to_string()
            .contains("CellCarrierB"));
        assert_eq!(
            "CellCarrierB".parse::<Medium>().unwrap(),
            Medium::CellCarrierB
        );
        assert_eq!("0.59 %".parse::<Medium>().unwrap(), Medium::CellCarrierB);
        assert_eq!("Water".parse::<Medium>().unwrap(), Medium::Water);
    }
}
