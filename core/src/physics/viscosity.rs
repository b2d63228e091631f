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
}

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
/// with [`Medium::valid_temperature`].
///
/// # Errors
/// A non-finite temperature, or a non-positive flow rate or channel width.
pub fn viscosity_mpa_s(
    medium: Medium,
    temperature_c: f64,
    flow_rate_ul_s: f64,
    channel_width_um: f64,
) -> Result<f64, ViscosityError> {
    if !temperature_c.is_finite() {
        return Err(ViscosityError::BadTemperature(temperature_c));
    }
    match medium.mc_coefficients() {
        None => {
            let d = 20.0 - temperature_c;
            let e = d * (1.2378 - 1.303e-3 * d + 3.06e-6 * d * d + 2.55e-8 * d * d * d)
                / (96.0 + temperature_c);
            Ok(1.002 * 10f64.powf(e))
        }
        Some((a, b)) => {
            let q = positive("flow rate (µL/s)", flow_rate_ul_s)?;
            let l_mm = positive("channel width (µm)", channel_width_um)? * 1e-3;
            let tk = temperature_c + 273.15;
            let k = a * (3379.7 / tk).exp();
            let n = 0.00223 * tk + b;
            let shear = 8.0 * q / (l_mm * l_mm * l_mm) * (0.6671 + 0.2121 / n);
            Ok(1000.0 * k * shear.powf(n - 1.0))
        }
    }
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
