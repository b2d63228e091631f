//! Measurement metadata: what a file (or the acquisition software) says about the
//! measurement, what the user overrides, and the resolved set the physics needs.
//!
//! [`RawMeta`] holds what a source stores, every item optional (`.rtdc` root
//! attributes `imaging:pixel size`, `setup:flow rate`, `setup:channel width`,
//! `setup:medium`, `setup:temperature`, `setup:chip region`, …). [`Overrides`] holds
//! the command-line values. [`Measurement::resolve`] combines them (overrides win) and
//! fails with an error that names the attribute *and* the flag when something needed is
//! missing or invalid.

use crate::physics::{self, Medium, ViscosityError};
use serde::{Deserialize, Serialize};

/// Metadata as stored by a source; `None` where the source has no such item.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RawMeta {
    /// `imaging:pixel size`, µm/pixel.
    pub pixel_size_um: Option<f64>,
    /// `setup:flow rate` (total: sample + sheath), µL/s.
    pub flow_rate_ul_s: Option<f64>,
    /// `setup:channel width`, µm.
    pub channel_width_um: Option<f64>,
    /// `setup:medium`, e.g. "CellCarrierB".
    pub medium: Option<String>,
    /// `setup:temperature`, °C.
    pub temperature_c: Option<f64>,
    /// `setup:viscosity` or a user value, mPa·s.
    pub viscosity_mpa_s: Option<f64>,
    /// `setup:chip region`, "channel" or "reservoir".
    pub chip_region: Option<String>,
    /// `imaging:frame rate`, Hz.
    pub frame_rate_hz: Option<f64>,
    /// `experiment:sample`.
    pub sample: Option<String>,
}

/// Values given on the command line (or in a config); each wins over the file.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Overrides {
    pub pixel_size_um: Option<f64>,
    pub flow_rate_ul_s: Option<f64>,
    pub channel_width_um: Option<f64>,
    pub medium: Option<String>,
    pub temperature_c: Option<f64>,
    pub viscosity_mpa_s: Option<f64>,
}

/// Where the viscosity came from.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ViscositySource {
    /// Given directly (file or `--viscosity`).
    Given,
    /// Computed from medium, temperature, flow rate and channel width.
    Model { medium: Medium, extrapolated: bool },
}

/// The resolved measurement: everything the features and the laws need, validated.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Measurement {
    pub pixel_size_um: f64,
    pub flow_rate_ul_s: f64,
    pub channel_width_um: f64,
    pub viscosity_mpa_s: f64,
    /// `None` when the viscosity was given and no temperature was known.
    pub temperature_c: Option<f64>,
    pub viscosity_source: ViscositySource,
}

/// A metadata item that is missing or wrong. The message names the file attribute and
/// the command-line flag.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum MetaError {
    #[error("missing {what}: the input has no `{attribute}`; give it with {flag}")]
    Missing {
        what: &'static str,
        attribute: &'static str,
        flag: &'static str,
    },
    #[error("{what} = {value} is not valid ({why}); fix `{attribute}` or give {flag}")]
    Invalid {
        what: &'static str,
        attribute: &'static str,
        flag: &'static str,
        value: String,
        why: &'static str,
    },
}

struct Item {
    what: &'static str,
    attribute: &'static str,
    flag: &'static str,
}

const PIXEL: Item = Item {
    what: "pixel size (µm)",
    attribute: "imaging:pixel size",
    flag: "--pixel-size",
};
const FLOW: Item = Item {
    what: "flow rate (µL/s)",
    attribute: "setup:flow rate",
    flag: "--flow-rate",
};
const WIDTH: Item = Item {
    what: "channel width (µm)",
    attribute: "setup:channel width",
    flag: "--channel-width",
};
const TEMP: Item = Item {
    what: "temperature (°C)",
    attribute: "setup:temperature",
    flag: "--temperature",
};
const MEDIUM: Item = Item {
    what: "medium",
    attribute: "setup:medium",
    flag: "--medium (or --viscosity)",
};
const VISC: Item = Item {
    what: "viscosity (mPa·s)",
    attribute: "setup:viscosity",
    flag: "--viscosity",
};

fn positive(item: &Item, v: Option<f64>) -> Result<f64, MetaError> {
    let v = v.ok_or(MetaError::Missing {
        what: item.what,
        attribute: item.attribute,
        flag: item.flag,
    })?;
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(MetaError::Invalid {
            what: item.what,
            attribute: item.attribute,
            flag: item.flag,
            value: v.to_string(),
            why: "must be a positive finite number",
        })
    }
}

impl RawMeta {
    /// This metadata with every item of `o` that is set put in its place.
    pub fn with_overrides(&self, o: &Overrides) -> RawMeta {
        RawMeta {
            pixel_size_um: o.pixel_size_um.or(self.pixel_size_um),
            flow_rate_ul_s: o.flow_rate_ul_s.or(self.flow_rate_ul_s),
            channel_width_um: o.channel_width_um.or(self.channel_width_um),
            medium: o.medium.clone().or_else(|| self.medium.clone()),
            temperature_c: o.temperature_c.or(self.temperature_c),
            // A medium given on the command line means "compute it", unless a viscosity
            // is given there too.
            viscosity_mpa_s: o.viscosity_mpa_s.or(if o.medium.is_some() {
                None
            } else {
                self.viscosity_mpa_s
            }),
            chip_region: self.chip_region.clone(),
            frame_rate_hz: self.frame_rate_hz,
            sample: self.sample.clone(),
        }
    }
}

impl Measurement {
    /// Resolves `raw` with `overrides` applied.
    ///
    /// # Errors
    /// [`MetaError`] naming the attribute and the flag of the first item that is
    /// missing or invalid.
    pub fn resolve(raw: &RawMeta, overrides: &Overrides) -> Result<Measurement, MetaError> {
        let m = raw.with_overrides(overrides);
        let pixel_size_um = positive(&PIXEL, m.pixel_size_um)?;
        let flow_rate_ul_s = positive(&FLOW, m.flow_rate_ul_s)?;
        let channel_width_um = positive(&WIDTH, m.channel_width_um)?;
        if let Some(t) = m.temperature_c {
            if !t.is_finite() {
                return Err(MetaError::Invalid {
                    what: TEMP.what,
                    attribute: TEMP.attribute,
                    flag: TEMP.flag,
                    value: t.to_string(),
                    why: "must be finite",
                });
            }
        }
        if m.viscosity_mpa_s.is_some() {
            let viscosity_mpa_s = positive(&VISC, m.viscosity_mpa_s)?;
            return Ok(Measurement {
                pixel_size_um,
                flow_rate_ul_s,
                channel_width_um,
                viscosity_mpa_s,
                temperature_c: m.temperature_c,
                viscosity_source: ViscositySource::Given,
            });
        }
        let name = m.medium.as_deref().ok_or(MetaError::Missing {
            what: MEDIUM.what,
            attribute: MEDIUM.attribute,
            flag: MEDIUM.flag,
        })?;
        let medium: Medium = name.parse().map_err(|_| MetaError::Invalid {
            what: MEDIUM.what,
            attribute: MEDIUM.attribute,
            flag: MEDIUM.flag,
            value: format!("{name:?}"),
            why: "known media: CellCarrier (0.49 % MC-PBS), CellCarrierB (0.59 %), 0.83%, water",
        })?;
        let t = m.temperature_c.ok_or(MetaError::Missing {
            what: TEMP.what,
            attribute: TEMP.attribute,
            flag: "--temperature (needed to compute the viscosity; or give --viscosity)",
        })?;
        let viscosity_mpa_s = physics::viscosity_mpa_s(medium, t, flow_rate_ul_s, channel_width_um)
            .map_err(|e| {
                let temperature = |why| MetaError::Invalid {
                    what: TEMP.what,
                    attribute: TEMP.attribute,
                    flag: "--temperature (or --viscosity)",
                    value: t.to_string(),
                    why,
                };
                match e {
                    ViscosityError::NotLiquid(_) => temperature(
                        "outside 0–100 °C, where the aqueous medium is liquid; a misplaced \
                         decimal point?",
                    ),
                    ViscosityError::NotThinning(_) => temperature(
                        "the medium's viscosity model, extrapolated that far, no longer thins \
                         as it warms",
                    ),
                    ViscosityError::ThinnerThanWater { .. } => MetaError::Invalid {
                        what: FLOW.what,
                        attribute: FLOW.attribute,
                        flag: "--flow-rate (or --channel-width, or --viscosity)",
                        value: format!("{flow_rate_ul_s} through a {channel_width_um} µm channel"),
                        why: "the medium's viscosity model gives less than water's viscosity \
                              there, at a shear rate far beyond the model's: check the units of \
                              both, µL/s and µm",
                    },
                    e => MetaError::Invalid {
                        what: VISC.what,
                        attribute: VISC.attribute,
                        flag: VISC.flag,
                        value: e.to_string(),
                        why: "the viscosity model failed",
                    },
                }
            })?;
        Ok(Measurement {
            pixel_size_um,
            flow_rate_ul_s,
            channel_width_um,
            viscosity_mpa_s,
            temperature_c: Some(t),
            viscosity_source: ViscositySource::Model {
                medium,
                extrapolated: medium.extrapolates(t),
            },
        })
    }

    /// `ln(η·Q/L²)` in the K̂ convention, computed once per measurement.
    pub fn ln_scale(&self) -> f64 {
        physics::laws::ln_scale(
            self.viscosity_mpa_s,
            self.flow_rate_ul_s,
            self.channel_width_um,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dopc_raw() -> RawMeta {
        RawMeta {
            pixel_size_um: Some(0.34),
            flow_rate_ul_s: Some(0.04),
            channel_width_um: Some(20.0),
            medium: Some("CellCarrierB".into()),
            temperature_c: Some(23.7),
            ..RawMeta::default()
        }
    }

    #[test]
    fn resolves_viscosity_from_medium() {
        let m = Measurement::resolve(&dopc_raw(), &Overrides::default()).unwrap();
        assert!((m.viscosity_mpa_s - 6.273).abs() < 5e-4);
        assert_eq!(
            m.viscosity_source,
            ViscositySource::Model {
                medium: Medium::CellCarrierB,
                extrapolated: false
            }
        );
    }

    #[test]
    fn overrides_win() {
        let o = Overrides {
            flow_rate_ul_s: Some(0.08),
            ..Overrides::default()
        };
        let m = Measurement::resolve(&dopc_raw(), &o).unwrap();
        assert!((m.viscosity_mpa_s - 4.713).abs() < 5e-4);
        let o = Overrides {
            viscosity_mpa_s: Some(6.3),
            ..Overrides::default()
        };
        assert_eq!(
            Measurement::resolve(&dopc_raw(), &o)
                .unwrap()
                .viscosity_mpa_s,
            6.3
        );
        let o = Overrides {
            medium: Some("water".into()),
            temperature_c: Some(20.0),
            ..Overrides::default()
        };
        assert!(
            (Measurement::resolve(&dopc_raw(), &o)
                .unwrap()
                .viscosity_mpa_s
                - 1.002)
                .abs()
                < 1e-9
        );
    }

    #[test]
    fn missing_items_name_attribute_and_flag() {
        let raw = RawMeta {
            channel_width_um: None,
            ..dopc_raw()
        };
        let e = Measurement::resolve(&raw, &Overrides::default())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("setup:channel width") && e.contains("--channel-width"),
            "{e}"
        );
        let raw = RawMeta {
            temperature_c: None,
            ..dopc_raw()
        };
        let e = Measurement::resolve(&raw, &Overrides::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("--temperature"), "{e}");
        let raw = RawMeta {
            pixel_size_um: Some(-0.34),
            ..dopc_raw()
        };
        let e = Measurement::resolve(&raw, &Overrides::default())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("imaging:pixel size") && e.contains("-0.34"),
            "{e}"
        );
        let raw = RawMeta {
            medium: Some("honey".into()),
            ..dopc_raw()
        };
        let e = Measurement::resolve(&raw, &Overrides::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("honey") && e.contains("--medium"), "{e}");
    }

    /// A temperature where the medium is not liquid is refused, naming the attribute,
    /// the flag and the value; with the viscosity given it is only reported.
    #[test]
    fn temperature_outside_the_liquid_is_refused() {
        for t in [240.0, -4.0, 100.5] {
            let raw = RawMeta {
                temperature_c: Some(t),
                ..dopc_raw()
            };
            let e = Measurement::resolve(&raw, &Overrides::default())
                .unwrap_err()
                .to_string();
            assert!(
                e.contains("setup:temperature")
                    && e.contains("--temperature")
                    && e.contains(&t.to_string()),
                "{e}"
            );
            let given = Overrides {
                viscosity_mpa_s: Some(4.7),
                ..Overrides::default()
            };
            let m = Measurement::resolve(&raw, &given).unwrap();
            assert_eq!((m.viscosity_mpa_s, m.temperature_c), (4.7, Some(t)));
        }
        for t in [0.0, 100.0] {
            let raw = RawMeta {
                temperature_c: Some(t),
                ..dopc_raw()
            };
            assert!(
                Measurement::resolve(&raw, &Overrides::default()).is_ok(),
                "{t}"
            );
        }
    }

    #[test]
    fn extrapolation_is_flagged() {
        let raw = RawMeta {
            temperature_c: Some(40.0),
            ..dopc_raw()
        };
        let m = Measurement::resolve(&raw, &Overrides::default()).unwrap();
        assert_eq!(
            m.viscosity_source,
            ViscositySource::Model {
                medium: Medium::CellCarrierB,
                extrapolated: true
            }
        );
    }
}
