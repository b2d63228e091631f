//! The sort policy: from an event's measured values, its ln K and its class posterior
//! to a verdict (sort / no-sort / reject) with a reason code.
//!
//! Order of the checks — the first that applies decides:
//!
//! 1. **gates** (porosity, area, D): `Reject` with `REJECT_POROSITY`, `REJECT_AREA`,
//!    `REJECT_DEFORM`;
//! 2. `outside_law_range = "no_sort"` and the event is outside the laws' validity:
//!    `NoSort` / `OUTSIDE_LAW_RANGE` (default `"decide"`: decide as usual, flag only);
//! 3. `censored = "no_sort"` and the event is stiff-censored: `NoSort` /
//!    `STIFF_CENSORED` (default `"decide"`: the event goes to the stiffest class);
//! 4. the mixture is still warming up: `NoSort` / `WARMUP`;
//! 5. **target**: a class (`stiff`: the highest mean ln K, `soft`: the lowest vesicle
//!    class, i.e. index 1 when there is an outlier class, or an index) — the event's class
//!    is the target and its posterior ≥ `min_posterior`: `Sort` / `SORT`; target class
//!    but less confident: `NoSort` / `LOW_CONFIDENCE`; another class: `NoSort` /
//!    `NOT_TARGET`. Or a **K range** `{ k_min, k_max }` (N/m) on the event's direct K,
//!    which needs no mixture (outlier-class events are still not sorted when the
//!    mixture runs).
//!
//! The **deadline** is checked by the service after the decision is computed: if the
//! event is older than `deadline_us` when its decision is ready, the verdict becomes the
//! fail-safe (`no_sort` by default) with reason `DEADLINE`.

use crate::analysis::{Filters, Measured, RejectReason};
use crate::physics::LawFlags;
use guvsort_proto::{ReasonCode, Verdict};
use serde::{Deserialize, Serialize};

/// Which events to sort. In a config: `"stiff"`, `"soft"`, a class index, or
/// `{ k_min = …, k_max = … }` (N/m); anything else is refused with these forms named
/// (a derived untagged enum said only "data did not match any variant").
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(rename_all = "snake_case", untagged)]
pub enum Target {
    /// A named class: `"stiff"` or `"soft"`.
    Named(NamedTarget),
    /// A class index (0 = outlier class when there are ≥ 2 classes).
    Class(usize),
    /// Events whose direct K (N/m) lies in [k_min, k_max].
    KRange { k_min: f64, k_max: f64 },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NamedTarget {
    Stiff,
    Soft,
}

impl<'de> Deserialize<'de> for Target {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::{self, Unexpected};
        struct Forms;
        impl<'de> de::Visitor<'de> for Forms {
            type Value = Target;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str(
                    r#""stiff", "soft", a class index (0, 1, …) or { k_min = …, k_max = … } (N/m)"#,
                )
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<Target, E> {
                match v {
                    "stiff" => Ok(Target::Named(NamedTarget::Stiff)),
                    "soft" => Ok(Target::Named(NamedTarget::Soft)),
                    _ => Err(E::invalid_value(Unexpected::Str(v), &self)),
                }
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<Target, E> {
                usize::try_from(v)
                    .map(Target::Class)
                    .map_err(|_| E::invalid_value(Unexpected::Unsigned(v), &self))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<Target, E> {
                match u64::try_from(v) {
                    Ok(u) => self.visit_u64(u),
                    Err(_) => Err(E::invalid_value(Unexpected::Signed(v), &self)),
                }
            }
            fn visit_map<A: de::MapAccess<'de>>(self, mut m: A) -> Result<Target, A::Error> {
                let (mut k_min, mut k_max) = (None, None);
                while let Some(key) = m.next_key::<String>()? {
                    match key.as_str() {
                        "k_min" => k_min = Some(m.next_value::<f64>()?),
                        "k_max" => k_max = Some(m.next_value::<f64>()?),
                        other => return Err(de::Error::unknown_field(other, &["k_min", "k_max"])),
                    }
                }
                Ok(Target::KRange {
                    k_min: k_min.ok_or_else(|| de::Error::missing_field("k_min"))?,
                    k_max: k_max.ok_or_else(|| de::Error::missing_field("k_max"))?,
                })
            }
        }
        d.deserialize_any(Forms)
    }
}

/// What to do with a kind of event.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Handling {
    /// Decide as for any other event (the flag is still set).
    Decide,
    /// Never sort it; the reason names why.
    NoSort,
}

/// The policy's configuration (`[policy]` in a scene config).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PolicyConfig {
    pub target: Target,
    /// Minimum posterior of the target class to sort.
    pub min_posterior: f64,
    /// Per-event deadline from receipt to decision, µs; 0 = none.
    pub deadline_us: u64,
    /// Verdict when the deadline is missed.
    pub fail_safe: FailSafe,
    pub censored: Handling,
    pub outside_law_range: Handling,
    /// Gates on the event's measured values.
    pub gates: Filters,
}

/// The fail-safe verdict.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FailSafe {
    NoSort,
    Sort,
}

impl FailSafe {
    pub fn verdict(self) -> Verdict {
        match self {
            FailSafe::NoSort => Verdict::NoSort,
            FailSafe::Sort => Verdict::Sort,
        }
    }
}

impl Default for PolicyConfig {
    fn default() -> Self {
        PolicyConfig {
            target: Target::Named(NamedTarget::Stiff),
            min_posterior: 0.95,
            deadline_us: 1000,
            fail_safe: FailSafe::NoSort,
            censored: Handling::Decide,
            outside_law_range: Handling::Decide,
            gates: Filters::default(),
        }
    }
}

/// Why a policy configuration is invalid.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PolicyError {
    #[error("policy.min_posterior = {0} must be in [0, 1]")]
    Posterior(f64),
    #[error("policy.target k range [{0}, {1}] must be positive and ordered")]
    KRange(f64, f64),
    #[error("policy.gates: {0}")]
    Gates(String),
}

/// The state of the classifier when an event is decided.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Classification {
    /// The mixture is warming up.
    Warmup,
    /// No mixture stage (fixed K gate).
    None,
    /// The event's class, its posterior, and the number of classes.
    Class {
        class: usize,
        posterior: f64,
        n_classes: usize,
    },
}

impl PolicyConfig {
    /// # Errors
    /// A [`PolicyError`] naming the offending key.
    pub fn validate(&self) -> Result<(), PolicyError> {
        if !(0.0..=1.0).contains(&self.min_posterior) {
            return Err(PolicyError::Posterior(self.min_posterior));
        }
        if let Target::KRange { k_min, k_max } = self.target {
            if !(k_min.is_finite() && k_max.is_finite() && k_min > 0.0 && k_min < k_max) {
                return Err(PolicyError::KRange(k_min, k_max));
            }
        }
        let g = &self.gates;
        if !(g.max_area_ratio >= 1.0 && g.area_um.0 < g.area_um.1 && g.max_deform.is_finite()) {
            return Err(PolicyError::Gates(format!(
                "max_area_ratio {} (≥ 1), area_um {:?} (min < max), max_deform {}",
                g.max_area_ratio, g.area_um, g.max_deform
            )));
        }
        Ok(())
    }

    /// The target class index among `n_classes` classes, if the target is a class.
    pub fn target_class(&self, n_classes: usize) -> Option<usize> {
        match self.target {
            Target::Named(NamedTarget::Stiff) => n_classes.checked_sub(1),
            Target::Named(NamedTarget::Soft) => Some(if n_classes >= 2 {
                1.min(n_classes - 1)
            } else {
                0
            }),
            Target::Class(c) => (c < n_classes).then_some(c),
            Target::KRange { .. } => None,
        }
    }

    /// The gate reason code of an event that fails a gate, if any.
    pub fn gate(&self, m: &Measured, deform_corrected: f64) -> Option<ReasonCode> {
        self.gates.check(m, deform_corrected).map(|r| match r {
            RejectReason::Porosity => ReasonCode::REJECT_POROSITY,
            RejectReason::Area => ReasonCode::REJECT_AREA,
            RejectReason::Deform => ReasonCode::REJECT_DEFORM,
            RejectReason::Contour | RejectReason::NotFinite => ReasonCode::REJECT_CONTOUR,
        })
    }

    /// The verdict for an event that passed the gates.
    pub fn decide(&self, ln_k: f64, flags: LawFlags, c: Classification) -> (Verdict, ReasonCode) {
        if self.outside_law_range == Handling::NoSort && flags.contains(LawFlags::OUTSIDE_LAW_RANGE)
        {
            return (Verdict::NoSort, ReasonCode::OUTSIDE_LAW_RANGE);
        }
        if self.censored == Handling::NoSort && flags.contains(LawFlags::STIFF_CENSORED) {
            return (Verdict::NoSort, ReasonCode::STIFF_CENSORED);
        }
        match (self.target, c) {
            (_, Classification::Warmup) => (Verdict::NoSort, ReasonCode::WARMUP),
            (Target::KRange { k_min, k_max }, c) => {
                let outlier = matches!(c, Classification::Class { class: 0, n_classes, .. } if n_classes >= 2);
                let k = ln_k.exp();
                if !outlier && k >= k_min && k <= k_max {
                    (Verdict::Sort, ReasonCode::SORT)
                } else {
                    (Verdict::NoSort, ReasonCode::NOT_TARGET)
                }
            }
            (_, Classification::None) => (Verdict::NoSort, ReasonCode::NOT_TARGET),
            (
                _,
                Classification::Class {
                    class,
                    posterior,
                    n_classes,
                },
            ) => match self.target_class(n_classes) {
                Some(t) if t == class && posterior >= self.min_posterior => {
                    (Verdict::Sort, ReasonCode::SORT)
                }
                Some(t) if t == class => (Verdict::NoSort, ReasonCode::LOW_CONFIDENCE),
                _ => (Verdict::NoSort, ReasonCode::NOT_TARGET),
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn class(class: usize, posterior: f64) -> Classification {
        Classification::Class {
            class,
            posterior,
            n_classes: 3,
        }
    }

    /// Every form of a target reads from TOML and JSON (the config and the state
    /// file) and writes back the same; a wrong one is refused naming the forms.
    #[test]
    fn targets_read_in_every_form_and_refuse_others_naming_the_forms() {
        #[derive(Debug, serde::Deserialize, serde::Serialize)]
        struct W {
            target: Target,
        }
        let forms = [
            ("\"stiff\"", Target::Named(NamedTarget::Stiff)),
            ("\"soft\"", Target::Named(NamedTarget::Soft)),
            ("2", Target::Class(2)),
            (
                "{ k_min = 0.5, k_max = 4.0 }",
                Target::KRange {
                    k_min: 0.5,
                    k_max: 4.0,
                },
            ),
        ];
        for (text, want) in forms {
            let w: W = toml::from_str(&format!("target = {text}")).unwrap();
            assert_eq!(w.target, want, "{text}");
            let json = serde_json::to_string(&w).unwrap();
            assert_eq!(
                serde_json::from_str::<W>(&json).unwrap().target,
                want,
                "{json}"
            );
        }
        for bad in [
            "\"stif\"",
            "-1",
            "0.5",
            "{ k_min = 0.5 }",
            "{ k_min = 0.5, k_max = 1, kmax = 2 }",
        ] {
            let e = toml::from_str::<W>(&format!("target = {bad}"))
                .unwrap_err()
                .to_string();
            let named = e.contains(r#""stiff", "soft", a class index"#)
                || e.contains("k_max")
                || e.contains("kmax");
            assert!(
                named && !e.contains("did not match any variant"),
                "{bad}: {e}"
            );
        }
    }

    #[test]
    fn stiff_target() {
        let p = PolicyConfig::default();
        assert_eq!(
            p.decide(0.5, LawFlags::empty(), class(2, 0.99)),
            (Verdict::Sort, ReasonCode::SORT)
        );
        assert_eq!(
            p.decide(0.5, LawFlags::empty(), class(2, 0.90)),
            (Verdict::NoSort, ReasonCode::LOW_CONFIDENCE)
        );
        assert_eq!(
            p.decide(-1.5, LawFlags::empty(), class(1, 0.99)),
            (Verdict::NoSort, ReasonCode::NOT_TARGET)
        );
        assert_eq!(
            p.decide(-1.5, LawFlags::empty(), Classification::Warmup),
            (Verdict::NoSort, ReasonCode::WARMUP)
        );
        // Exactly at the threshold sorts.
        assert_eq!(
            p.decide(0.5, LawFlags::empty(), class(2, 0.95)).1,
            ReasonCode::SORT
        );
    }

    #[test]
    fn soft_and_index_targets() {
        let soft = PolicyConfig {
            target: Target::Named(NamedTarget::Soft),
            ..PolicyConfig::default()
        };
        assert_eq!(soft.target_class(3), Some(1));
        assert_eq!(soft.target_class(2), Some(1));
        assert_eq!(soft.target_class(1), Some(0));
        let idx = PolicyConfig {
            target: Target::Class(5),
            ..PolicyConfig::default()
        };
        assert_eq!(idx.target_class(3), None);
        assert_eq!(
            idx.decide(0.0, LawFlags::empty(), class(2, 1.0)).1,
            ReasonCode::NOT_TARGET
        );
    }

    #[test]
    fn k_range_needs_no_mixture_but_skips_outliers() {
        let p = PolicyConfig {
            target: Target::KRange {
                k_min: 1.0,
                k_max: 5.0,
            },
            ..PolicyConfig::default()
        };
        assert_eq!(
            p.decide(2f64.ln(), LawFlags::empty(), Classification::None)
                .1,
            ReasonCode::SORT
        );
        assert_eq!(
            p.decide(0.5f64.ln(), LawFlags::empty(), Classification::None)
                .1,
            ReasonCode::NOT_TARGET
        );
        assert_eq!(
            p.decide(2f64.ln(), LawFlags::empty(), class(0, 1.0)).1,
            ReasonCode::NOT_TARGET
        );
        assert!(PolicyConfig {
            target: Target::KRange {
                k_min: 5.0,
                k_max: 1.0
            },
            ..p
        }
        .validate()
        .is_err());
    }

    #[test]
    fn flags_handling() {
        let p = PolicyConfig {
            censored: Handling::NoSort,
            outside_law_range: Handling::NoSort,
            ..PolicyConfig::default()
        };
        assert_eq!(
            p.decide(3.0, LawFlags::STIFF_CENSORED, class(2, 1.0)),
            (Verdict::NoSort, ReasonCode::STIFF_CENSORED)
        );
        assert_eq!(
            p.decide(3.0, LawFlags::OUTSIDE_LAW_RANGE, class(2, 1.0)),
            (Verdict::NoSort, ReasonCode::OUTSIDE_LAW_RANGE)
        );
        let d = PolicyConfig::default();
        assert_eq!(
            d.decide(3.0, LawFlags::STIFF_CENSORED, class(2, 1.0)).1,
            ReasonCode::SORT
        );
    }

    #[test]
    fn gates_map_to_reasons() {
        let p = PolicyConfig::default();
        let m = |a, r| Measured {
            area_um: a,
            deform: 0.01,
            area_ratio: Some(r),
            area_msd: None,
            pos_x: None,
            size_x: None,
        };
        assert_eq!(p.gate(&m(100.0, 1.01), 0.01), None);
        assert_eq!(
            p.gate(&m(100.0, 1.2), 0.01),
            Some(ReasonCode::REJECT_POROSITY)
        );
        assert_eq!(p.gate(&m(20.0, 1.0), 0.01), Some(ReasonCode::REJECT_AREA));
        assert_eq!(p.gate(&m(100.0, 1.0), 0.2), Some(ReasonCode::REJECT_DEFORM));
        assert_eq!(
            p.gate(&m(f64::NAN, 1.0), 0.01),
            Some(ReasonCode::REJECT_CONTOUR)
        );
    }

    #[test]
    fn config_parses_from_toml() {
        let p: PolicyConfig = toml::from_str("target = \"soft\"\nmin_posterior = 0.9\n").unwrap();
        assert_eq!(p.target, Target::Named(NamedTarget::Soft));
        let p: PolicyConfig = toml::from_str("target = 2\n").unwrap();
        assert_eq!(p.target, Target::Class(2));
        let p: PolicyConfig = toml::from_str("target = { k_min = 1.0, k_max = 4.0 }\n").unwrap();
        assert_eq!(
            p.target,
            Target::KRange {
                k_min: 1.0,
                k_max: 4.0
            }
        );
        let e = toml::from_str::<PolicyConfig>("min_posterier = 0.9\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("min_posterier"), "{e}");
    }
}
