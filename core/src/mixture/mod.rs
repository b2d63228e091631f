//! Gaussian mixtures on x = ln K (K in N/m), the population model of the paper's
//! "combined fitting" (SCIENCE §6).
//!
//! Why this module exists: the direct law gives one ln K per event; the events of a
//! measurement are a mix of vesicle populations plus outliers (doublets, bad contours:
//! too high D, hence too low K). A 1-D Gaussian mixture on ln K separates them; each
//! event is hard-assigned to its most probable component, and the component with the
//! lowest mean is the outlier class. [`batch`] fits the mixture offline (EM, several
//! initialisations, BIC for the number of components); [`online`] keeps it up to date
//! in the live service without allocating per event. [`fit_xd`] fits the
//! **deconvolved** mixture when each event's measurement-error variance of x is known
//! (each event contributes N(xᵢ; μⱼ, σⱼ² + eᵢ), so σⱼ is the population's own spread,
//! not the camera's), and [`refine`] runs EM from a given model to its local optimum;
//! [`Gmm::log_pdf_xd`], [`Gmm::posteriors_xd`] and [`Gmm::mean_log_likelihood_xd`]
//! evaluate a model on such events.
//!
//! A [`Gmm`] built by [`Gmm::new`] or by a batch fit has its components **sorted by
//! mean** (index 0 = lowest mean = outlier class). A snapshot of an online model
//! ([`online::OnlineGmm::model`]) keeps the online labels instead
//! ([`Gmm::new_labelled`]), so that a component's index is its identity over time.
//!
//! Density of component j (x in ln(N/m), domain all reals):
//! `ln N(x; μⱼ, σⱼ) = −½·ln(2π) − ln σⱼ − ½·((x − μⱼ)/σⱼ)²`, and of the mixture
//! `ln p(x) = logsumexp_j (ln wⱼ + ln N(x; μⱼ, σⱼ))`.

pub mod batch;
pub mod deconv;
pub mod fast_exp;
pub mod model;
pub mod online;

pub use batch::{fit, fit_xd, refine, Components, FitOptions, FitResult};
pub use deconv::{DeconvOptions, DeformObs};
pub use model::{FitEvent, MixtureKind, ModelFit};
pub use online::{ComponentState, OnlineGmm, OnlineParams, OnlineState};

/// Largest number of components of any mixture here: evaluation, batch EM and the
/// online model use fixed arrays of this size (no allocation per event).
pub const MAX_COMPONENTS: usize = 8;

/// ½·ln(2π).
pub(crate) const HALF_LN_2PI: f64 = 0.918_938_533_204_672_8;

/// Errors of the mixture code. Every constructor validates its input and returns one
/// of these rather than producing NaN later.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum MixtureError {
    #[error("no events to fit a mixture to")]
    Empty,
    #[error("value at index {index} is not finite ({value})")]
    NonFinite { index: usize, value: f64 },
    #[error("a mixture needs at least one component (got {0})")]
    NoComponents(usize),
    #[error("{0} components requested; at most {max} are supported", max = MAX_COMPONENTS)]
    TooManyComponents(usize),
    #[error("option {name} = {value} is invalid: {why}")]
    InvalidOption {
        name: &'static str,
        value: f64,
        why: &'static str,
    },
    #[error("invalid mixture model: {0}")]
    InvalidModel(&'static str),
    /// [`fit_xd`]/[`refine`]: the values and their error variances differ in length.
    #[error("{x} values but {err_var} error variances")]
    LengthMismatch { x: usize, err_var: usize },
    /// [`fit_xd`]/[`refine`]: an error variance that is not finite and ≥ 0.
    #[error("error variance at index {index} is not finite and >= 0 ({value})")]
    InvalidErrorVariance { index: usize, value: f64 },
}

/// A 1-D Gaussian mixture: weights wⱼ (sum 1, each > 0), means μⱼ and standard
/// deviations σⱼ > 0, in the units of x (ln(N/m) here).
/// Deserialisation goes through [`Gmm::new_labelled`], so a stored model is validated
/// like a constructed one (and keeps its stored order).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(try_from = "GmmParts")]
pub struct Gmm {
    weights: Vec<f64>,
    means: Vec<f64>,
    sds: Vec<f64>,
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct GmmParts {
    weights: Vec<f64>,
    means: Vec<f64>,
    sds: Vec<f64>,
}

impl TryFrom<GmmParts> for Gmm {
    type Error = MixtureError;
    fn try_from(p: GmmParts) -> Result<Gmm, MixtureError> {
        Gmm::new_labelled(p.weights, p.means, p.sds)
    }
}

impl Gmm {
    /// A mixture with its components sorted by mean (ties keep their given order).
    /// Weights are normalised to sum 1.
    ///
    /// # Errors
    /// [`MixtureError::NoComponents`] for no components,
    /// [`MixtureError::TooManyComponents`] for more than [`MAX_COMPONENTS`] (= 8; keeps
    /// every evaluation allocation-free); [`MixtureError::InvalidModel`]
    /// when the lengths differ, a weight is not finite and > 0, a mean is not finite or
    /// an sd is not finite and > 0.
    pub fn new(weights: Vec<f64>, means: Vec<f64>, sds: Vec<f64>) -> Result<Gmm, MixtureError> {
        let g = Gmm::new_labelled(weights, means, sds)?;
        let mut idx: Vec<usize> = (0..g.means.len()).collect();
        idx.sort_by(|&a, &b| g.means[a].total_cmp(&g.means[b]));
        Ok(Gmm {
            weights: idx.iter().map(|&i| g.weights[i]).collect(),
            means: idx.iter().map(|&i| g.means[i]).collect(),
            sds: idx.iter().map(|&i| g.sds[i]).collect(),
        })
    }

    /// Like [`Gmm::new`] but keeps the given component order (labels), not sorted by
    /// mean. Used for snapshots of an online model whose labels must not change.
    ///
    /// # Errors
    /// As [`Gmm::new`].
    pub fn new_labelled(
        weights: Vec<f64>,
        means: Vec<f64>,
        sds: Vec<f64>,
    ) -> Result<Gmm, MixtureError> {
        let k = weights.len();
        if k == 0 {
            return Err(MixtureError::NoComponents(0));
        }
        if k > MAX_COMPONENTS {
            return Err(MixtureError::TooManyComponents(k));
        }
        if means.len() != k || sds.len() != k {
            return Err(MixtureError::InvalidModel(
                "weights, means and sds differ in length",
            ));
        }
        if weights.iter().any(|w| !(w.is_finite() && *w > 0.0)) {
            return Err(MixtureError::InvalidModel("weights must be finite and > 0"));
        }
        if means.iter().any(|m| !m.is_finite()) {
            return Err(MixtureError::InvalidModel("means must be finite"));
        }
        if sds.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
            return Err(MixtureError::InvalidModel("sds must be finite and > 0"));
        }
        let total: f64 = weights.iter().sum();
        if !(total.is_finite() && total > 0.0) {
            return Err(MixtureError::InvalidModel(
                "weights must have a finite positive sum",
            ));
        }
        Ok(Gmm {
            weights: weights.iter().map(|w| w / total).collect(),
            means,
            sds,
        })
    }

    pub fn n_components(&self) -> usize {
        self.weights.len()
    }
    pub fn weights(&self) -> &[f64] {
        &self.weights
    }
    pub fn means(&self) -> &[f64] {
        &self.means
    }
    pub fn sds(&self) -> &[f64] {
        &self.sds
    }

    /// Writes `ln wⱼ + ln N(x; μⱼ, σⱼ)` into `out[..k]` and returns their maximum.
    ///
    /// Far tails: x is first clamped to `[min μ − R, max μ + R]` with
    /// `R = 1e100·min σ`; there every component's density is below e^(−1e199) already,
    /// the ordering of the components (the widest one wins far out) is kept, and z²
    /// cannot overflow. So the result is finite for every finite x (also ±1e300).
    fn log_terms(&self, x: f64, out: &mut [f64]) -> f64 {
        log_terms(&self.weights, &self.means, &self.sds, x, out)
    }

    /// ln p(x), the mixture's log-density at x (x in the units of the means). Finite
    /// for every finite x: beyond `R = 1e100·min σ` outside the means x is clamped, so
    /// far out the value (below about −1e199) is a finite stand-in for "−∞".
    pub fn log_pdf(&self, x: f64) -> f64 {
        let mut t = [0.0; MAX_COMPONENTS];
        let k = self.n_components();
        let m = self.log_terms(x, &mut t[..k]);
        m + t[..k].iter().map(|v| (v - m).exp()).sum::<f64>().ln()
    }

    /// Posterior probabilities P(j | x) into `out[..k]` (log-sum-exp, no allocation);
    /// returns the most probable component (lowest index on ties). They sum to 1 within
    /// rounding and are finite for every finite x.
    ///
    /// # Panics
    /// When `out.len() < self.n_components()`.
    pub fn posteriors(&self, x: f64, out: &mut [f64]) -> usize {
        let k = self.n_components();
        assert!(
            out.len() >= k,
            "posteriors: buffer of {} for {} components",
            out.len(),
            k
        );
        let out = &mut out[..k];
        let m = self.log_terms(x, out);
        normalise_log(out, m)
    }

    /// Mean log-likelihood per event, `(1/n)·Σᵢ ln p(xᵢ)`; `None` for an empty slice.
    pub fn mean_log_likelihood(&self, x: &[f64]) -> Option<f64> {
        if x.is_empty() {
            return None;
        }
        Some(x.iter().map(|&v| self.log_pdf(v)).sum::<f64>() / x.len() as f64)
    }

    /// Number of free parameters of a 1-D k-component mixture: k means, k variances,
    /// k − 1 weights, `p = 3k − 1`.
    pub fn n_parameters(&self) -> usize {
        3 * self.n_components() - 1
    }

    /// Bayesian information criterion on the events `x` (lower is better), as in
    /// scikit-learn: `BIC = −2·Σᵢ ln p(xᵢ) + p·ln n`, p = 3k − 1. `+∞` for an empty
    /// slice (no evidence).
    pub fn bic(&self, x: &[f64]) -> f64 {
        match self.mean_log_likelihood(x) {
            Some(ll) => bic_from(ll, x.len(), self.n_components()),
            None => f64::INFINITY,
        }
    }
}

/// An error variance as the deconvolved evaluations use it: NaN and negative values
/// count as 0 (no error), +∞ as `f64::MAX`.
fn sane_err_var(e: f64) -> f64 {
    if e > 0.0 {
        e.min(f64::MAX)
    } else {
        0.0
    }
}

/// Deconvolved evaluation ("extreme deconvolution", [`batch::fit_xd`]): an event
/// measured at x with a known measurement-error variance e (x units², e.g.
/// (ln(N/m))²) has the density `Σⱼ wⱼ N(x; μⱼ, σⱼ² + e)` under the mixture of true
/// values. All allocation-free; for e = 0 each equals its plain counterpart exactly.
/// e should be finite and ≥ 0; NaN or negative e counts as 0, +∞ as `f64::MAX`.
impl Gmm {
    /// `ln wⱼ + ln N(x; μⱼ, σⱼ² + e)` into `out[..k]`, returns the maximum; the far-tail
    /// clamp of [`Gmm::log_pdf`] with the widened sds √(σⱼ² + e) (by `hypot`, no
    /// overflow).
    fn log_terms_xd(&self, x: f64, e: f64, out: &mut [f64]) -> f64 {
        let e = sane_err_var(e);
        if e == 0.0 {
            return self.log_terms(x, out);
        }
        let k = self.n_components();
        let mut sd = [0.0; MAX_COMPONENTS];
        let se = e.sqrt();
        for (s, own) in sd[..k].iter_mut().zip(&self.sds) {
            *s = own.hypot(se);
        }
        log_terms(&self.weights, &self.means, &sd[..k], x, out)
    }

    /// ln p(x | e) = ln Σⱼ wⱼ N(x; μⱼ, σⱼ² + e): the log-density of a measured value x
    /// with error variance e. Finite for every finite x (as [`Gmm::log_pdf`]).
    pub fn log_pdf_xd(&self, x: f64, e: f64) -> f64 {
        let mut t = [0.0; MAX_COMPONENTS];
        let k = self.n_components();
        let m = self.log_terms_xd(x, e, &mut t[..k]);
        m + t[..k].iter().map(|v| (v - m).exp()).sum::<f64>().ln()
    }

    /// Posteriors P(j | x, e) ∝ wⱼ N(x; μⱼ, σⱼ² + e) into `out[..k]`; returns the most
    /// probable component (lowest index on ties). Sum to 1 within rounding.
    ///
    /// # Panics
    /// When `out.len() < self.n_components()`.
    pub fn posteriors_xd(&self, x: f64, e: f64, out: &mut [f64]) -> usize {
        let k = self.n_components();
        assert!(
            out.len() >= k,
            "posteriors_xd: buffer of {} for {} components",
            out.len(),
            k
        );
        let out = &mut out[..k];
        let m = self.log_terms_xd(x, e, out);
        normalise_log(out, m)
    }

    /// Mean log-likelihood per event of measured values `x` with error variances `e`,
    /// `(1/n)·Σᵢ ln p(xᵢ | eᵢ)` (nats); `None` for empty slices or slices of different
    /// lengths.
    pub fn mean_log_likelihood_xd(&self, x: &[f64], e: &[f64]) -> Option<f64> {
        if x.is_empty() || x.len() != e.len() {
            return None;
        }
        Some(
            x.iter()
                .zip(e)
                .map(|(&v, &ev)| self.log_pdf_xd(v, ev))
                .sum::<f64>()
                / x.len() as f64,
        )
    }
}

/// BIC from a mean log-likelihood: `−2·n·ll + (3k − 1)·ln n`.
pub(crate) fn bic_from(mean_ll: f64, n: usize, k: usize) -> f64 {
    -2.0 * n as f64 * mean_ll + (3 * k - 1) as f64 * (n as f64).ln()
}

/// Shared by [`Gmm`] and the online model (which stores fixed arrays).
pub(crate) fn log_terms(
    weights: &[f64],
    means: &[f64],
    sds: &[f64],
    x: f64,
    out: &mut [f64],
) -> f64 {
    let k = out.len();
    let (mut lo, mut hi, mut smin) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY);
    for j in 0..k {
        lo = lo.min(means[j]);
        hi = hi.max(means[j]);
        smin = smin.min(sds[j]);
    }
    let r = 1e100 * smin;
    let xc = x.clamp(lo - r, hi + r);
    let mut best = f64::NEG_INFINITY;
    for j in 0..k {
        let z = (xc - means[j]) / sds[j];
        let t = weights[j].ln() - sds[j].ln() - HALF_LN_2PI - 0.5 * (z * z).min(f64::MAX);
        out[j] = t;
        if t > best {
            best = t;
        }
    }
    best
}

/// ln of the standard normal survival function, ln(1 − Φ(z)), finite for every finite z:
/// `erfc` for z < 8, the asymptotic series ln φ(z) − ln z + ln(1 − 1/z² + 3/z⁴ − 15/z⁶
/// + 105/z⁸) beyond (relative error below 1e-6 there).
pub fn ln_normal_sf(z: f64) -> f64 {
    if z < 8.0 {
        (0.5 * crate::population::erfc(z / std::f64::consts::SQRT_2))
            .max(f64::MIN_POSITIVE)
            .ln()
    } else {
        let z = z.min(1e150);
        let z2 = z * z;
        let u = 1.0 / z2;
        -0.5 * z2 - HALF_LN_2PI - z.ln()
            + (1.0 - u * (1.0 - 3.0 * u * (1.0 - 5.0 * u * (1.0 - 7.0 * u)))).ln()
    }
}

/// Posteriors of a **censored** observation, x ≥ `x_floor` (a stiff event whose ln K is
/// only a lower bound): P(j | x ≥ x₀) ∝ wⱼ·(1 − Φ((x₀ − μⱼ)/σⱼ)), in log space, into
/// `out[..k]`; returns the argmax. No allocation.
pub(crate) fn censored_terms(
    weights: &[f64],
    means: &[f64],
    sds: &[f64],
    x_floor: f64,
    out: &mut [f64],
) -> usize {
    let mut m = f64::NEG_INFINITY;
    for j in 0..weights.len() {
        let t = weights[j].ln() + ln_normal_sf((x_floor - means[j]) / sds[j]);
        out[j] = t;
        m = m.max(t);
    }
    normalise_log(&mut out[..weights.len()], m)
}

impl Gmm {
    /// Posteriors of a censored observation x ≥ `x_floor` into `out[..k]`; returns the
    /// argmax. See `censored_terms`.
    ///
    /// # Panics
    /// When `out.len() < self.n_components()`.
    pub fn censored_posteriors(&self, x_floor: f64, out: &mut [f64]) -> usize {
        censored_terms(&self.weights, &self.means, &self.sds, x_floor, out)
    }
}

/// Turns log terms with maximum `m` into probabilities in place; returns the argmax.
pub(crate) fn normalise_log(out: &mut [f64], m: f64) -> usize {
    let mut sum = 0.0;
    let mut arg = 0;
    let mut best = f64::NEG_INFINITY;
    for (j, v) in out.iter_mut().enumerate() {
        if *v > best {
            best = *v;
            arg = j;
        }
        *v = (*v - m).exp();
        sum += *v;
    }
    // sum ≥ 1 (the maximum contributes exp(0) = 1), so this never divides by zero.
    for v in out.iter_mut() {
        *v /= sum;
    }
    arg
}

#[cfg(test)]
mod tests {
    use super::*;

    fn two() -> Gmm {
        Gmm::new(vec![0.3, 0.7], vec![1.0, -1.0], vec![0.5, 2.0]).unwrap()
    }

    /// ln(1 − Φ(z)) against tabulated values (Abramowitz & Stegun 26.2): 1 − Φ(0) = 0.5,
    /// 1 − Φ(1.96) = 0.0249979, 1 − Φ(5) = 2.866516e-7, 1 − Φ(10) = 7.619853e-24.
    #[test]
    fn normal_survival_reference_values() {
        for (z, p) in [
            (0.0, 0.5),
            (1.96, 0.024997895),
            (5.0, 2.8665157e-7),
            (10.0, 7.6198530e-24),
            (-3.0, 0.99865010),
        ] {
            let got = ln_normal_sf(z);
            assert!(
                (got - f64::ln(p)).abs() < 2e-6,
                "z = {z}: {got} vs {}",
                f64::ln(p)
            );
        }
        assert!(ln_normal_sf(1e200).is_finite());
        // Continuity at the switch between the two branches.
        assert!((ln_normal_sf(8.0 - 1e-9) - ln_normal_sf(8.0)).abs() < 1e-5);
    }

    /// A censored value far above every mean goes to the widest/highest component; its
    /// posteriors sum to 1 and agree with the direct formula where that is computable.
    #[test]
    fn censored_posteriors_closed_form() {
        let g = Gmm::new(vec![0.5, 0.5], vec![-1.5, 1.0], vec![0.5, 1.0]).unwrap();
        let mut out = [0.0; 2];
        let c = g.censored_posteriors(0.0, &mut out);
        let sf = |z: f64| 0.5 * crate::population::erfc(z / std::f64::consts::SQRT_2);
        let (a, b) = (0.5 * sf(1.5 / 0.5), 0.5 * sf(-1.0));
        assert_eq!(c, 1);
        assert!((out[1] - b / (a + b)).abs() < 1e-12, "{out:?}");
        assert!((out[0] + out[1] - 1.0).abs() < 1e-15);
        let c = g.censored_posteriors(1e6, &mut out);
        assert_eq!(c, 1);
        assert!(out.iter().all(|p| p.is_finite()));
    }

    #[test]
    fn sorted_and_normalised() {
        let g = Gmm::new(vec![3.0, 7.0], vec![1.0, -1.0], vec![0.5, 2.0]).unwrap();
        assert_eq!(g.means(), &[-1.0, 1.0]);
        assert_eq!(g.sds(), &[2.0, 0.5]);
        assert!((g.weights()[0] - 0.7).abs() < 1e-15 && (g.weights()[1] - 0.3).abs() < 1e-15);
        let l = Gmm::new_labelled(vec![3.0, 7.0], vec![1.0, -1.0], vec![0.5, 2.0]).unwrap();
        assert_eq!(l.means(), &[1.0, -1.0]);
    }

    #[test]
    fn rejects_bad_models() {
        assert_eq!(
            Gmm::new(vec![], vec![], vec![]),
            Err(MixtureError::NoComponents(0))
        );
        assert!(Gmm::new(vec![1.0], vec![0.0, 1.0], vec![1.0]).is_err());
        assert!(Gmm::new(vec![0.0, 1.0], vec![0.0, 1.0], vec![1.0, 1.0]).is_err());
        assert!(Gmm::new(vec![1.0], vec![f64::NAN], vec![1.0]).is_err());
        assert!(Gmm::new(vec![1.0], vec![0.0], vec![0.0]).is_err());
        assert!(Gmm::new(vec![1.0], vec![0.0], vec![f64::INFINITY]).is_err());
    }

    /// Closed form: log_pdf of a two-component mixture evaluated by hand.
    #[test]
    fn log_pdf_closed_form() {
        let g = two();
        for x in [-3.0, 0.0, 0.7, 4.0] {
            let n = |m: f64, s: f64| {
                (-(x - m) * (x - m) / (2.0 * s * s)).exp()
                    / (s * (2.0 * std::f64::consts::PI).sqrt())
            };
            let p = 0.7 * n(-1.0, 2.0) + 0.3 * n(1.0, 0.5);
            assert!((g.log_pdf(x) - p.ln()).abs() < 1e-12, "x = {x}");
            let mut post = [0.0; 2];
            let arg = g.posteriors(x, &mut post);
            assert!((post[0] - 0.7 * n(-1.0, 2.0) / p).abs() < 1e-12);
            assert_eq!(arg, if post[0] >= post[1] { 0 } else { 1 });
        }
    }

    /// Far tails: finite, sum to 1, and the widest component wins.
    #[test]
    fn far_tails_are_finite() {
        let g = two();
        for x in [1e300, -1e300, f64::MAX, -f64::MAX, 1e20] {
            let mut post = [0.0; 2];
            let arg = g.posteriors(x, &mut post);
            assert!(post.iter().all(|p| p.is_finite()));
            assert!((post.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            assert_eq!(arg, 0, "x = {x}: the sd-2 component dominates far out");
            assert!(g.log_pdf(x).is_finite() && g.log_pdf(x) < -1e30);
        }
    }

    #[test]
    fn serde_validates() {
        let g = two();
        let back: Gmm = serde_json::from_str(&serde_json::to_string(&g).unwrap()).unwrap();
        assert_eq!(back, g);
        assert!(
            serde_json::from_str::<Gmm>(r#"{"weights":[1.0],"means":[0.0],"sds":[-1.0]}"#).is_err()
        );
        assert!(
            serde_json::from_str::<Gmm>(r#"{"weights":[1.0,1.0],"means":[0.0],"sds":[1.0]}"#)
                .is_err()
        );
    }

    /// BIC = −2·Σ ln p + (3k − 1)·ln n by hand.
    #[test]
    fn bic_by_hand() {
        let g = two();
        let x = [0.1, -0.5, 2.0];
        let s: f64 = x.iter().map(|&v| g.log_pdf(v)).sum();
        assert!((g.bic(&x) - (-2.0 * s + 5.0 * 3f64.ln())).abs() < 1e-12);
        assert_eq!(g.bic(&[]), f64::INFINITY);
    }

    /// With e = 0 the deconvolved evaluations are the plain ones, bit for bit; with
    /// e > 0 they are the mixture with widened variances σⱼ² + e, by hand.
    #[test]
    fn xd_evaluations_closed_form() {
        let g = two();
        let mut a = [0.0; 2];
        let mut b = [0.0; 2];
        for x in [-3.0, 0.0, 0.7, 4.0, 1e300, -1e300] {
            assert_eq!(g.log_pdf_xd(x, 0.0), g.log_pdf(x));
            assert_eq!(g.posteriors_xd(x, 0.0, &mut a), g.posteriors(x, &mut b));
            assert_eq!(a, b);
        }
        let xs = [0.1, -0.5, 2.0];
        assert_eq!(
            g.mean_log_likelihood_xd(&xs, &[0.0; 3]),
            g.mean_log_likelihood(&xs)
        );
        assert_eq!(g.mean_log_likelihood_xd(&xs, &[0.0; 2]), None);
        assert_eq!(g.mean_log_likelihood_xd(&[], &[]), None);
        let n = |x: f64, m: f64, v: f64| {
            (-(x - m) * (x - m) / (2.0 * v)).exp() / (2.0 * std::f64::consts::PI * v).sqrt()
        };
        for (x, e) in [(-3.0, 0.3), (0.0, 1.0), (0.7, 0.01), (4.0, 7.5)] {
            let p0 = 0.7 * n(x, -1.0, 4.0 + e);
            let p1 = 0.3 * n(x, 1.0, 0.25 + e);
            assert!(
                (g.log_pdf_xd(x, e) - (p0 + p1).ln()).abs() < 1e-12,
                "x = {x}, e = {e}"
            );
            let arg = g.posteriors_xd(x, e, &mut a);
            assert!((a[0] - p0 / (p0 + p1)).abs() < 1e-12 && (a[1] - p1 / (p0 + p1)).abs() < 1e-12);
            assert_eq!(arg, usize::from(p1 > p0));
        }
        let m = g.mean_log_likelihood_xd(&[-3.0, 0.0], &[0.3, 1.0]).unwrap();
        assert!((m - 0.5 * (g.log_pdf_xd(-3.0, 0.3) + g.log_pdf_xd(0.0, 1.0))).abs() < 1e-15);
    }

    /// Hostile error variances: NaN and negative count as 0, ∞ and f64::MAX stay finite.
    #[test]
    fn xd_evaluations_hostile() {
        let g = Gmm::new(vec![0.5, 0.5], vec![0.0, 1e200], vec![1e-200, 1e200]).unwrap();
        let mut post = [0.0; 2];
        for e in [
            f64::NAN,
            -1.0,
            0.0,
            1e-300,
            1.0,
            1e300,
            f64::MAX,
            f64::INFINITY,
        ] {
            for x in [0.0, 1e300, -1e300, 5.0] {
                let l = g.log_pdf_xd(x, e);
                assert!(l.is_finite(), "x {x} e {e}: {l}");
                g.posteriors_xd(x, e, &mut post);
                assert!(
                    post.iter().all(|p| p.is_finite())
                        && (post.iter().sum::<f64>() - 1.0).abs() < 1e-12,
                    "x {x} e {e}: {post:?}"
                );
            }
        }
        assert_eq!(g.log_pdf_xd(3.0, f64::NAN), g.log_pdf(3.0));
        assert_eq!(g.log_pdf_xd(3.0, -2.0), g.log_pdf(3.0));
    }
}
