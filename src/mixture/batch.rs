//! Batch EM fit of a 1-D Gaussian mixture on x = ln K: step 2 of the paper's combined
//! fitting (SCIENCE §6), and the warm-up model of the online mixture.
//!
//! Why: the paper fits 2 components (vesicles + outliers) or 3 (two vesicle kinds +
//! outliers) with scikit-learn's `GaussianMixture`. This is the same estimator
//! (maximum likelihood by EM, several initialisations, best likelihood kept), checked
//! against scikit-learn on fixtures (`scripts/make_gmm_fixture.py`).
//!
//! Algorithm ([`fit`]):
//! 1. The data are copied and **sorted** (so the fit does not depend on the input
//!    order, bit for bit), then **centred and scaled**: y = (x − x̄)/s_x with s_x the
//!    population sd of x (1 when all values are equal). This avoids cancellation for a
//!    large offset with a tiny spread (x = 1e6 + 1e-4·noise) and makes the fit
//!    equivariant under x → a·x + b (a > 0). Results are mapped back to x units.
//! 2. k is reduced to the number of distinct values when it exceeds it (a mixture of
//!    more components than distinct points has no maximum-likelihood fit: components
//!    collapse onto single points). [`FitResult::requested_components`] keeps the
//!    request; `model.n_components()` is what was fitted.
//! 3. `n_init` initialisations, deterministic from `seed`: trial 0 splits the sorted
//!    data into k equal-count blocks; the others place k-means++ centres (first centre
//!    uniform, then each with probability ∝ squared distance to the nearest chosen one,
//!    drawn with [`crate::rng::Rng`]) and refine them with Lloyd's k-means (≤ 100
//!    rounds). Initial weights, means and variances come from the hard partition.
//! 4. EM with a log-space E-step (log-sum-exp) and the M-step
//!    `Nⱼ = Σᵢ rᵢⱼ + 10·ε`, `wⱼ = Nⱼ/ΣN`, `μⱼ = Σᵢ rᵢⱼ·yᵢ/Nⱼ`,
//!    `σⱼ² = max(Σᵢ rᵢⱼ·(yᵢ − μⱼ)²/Nⱼ, var_floor/s_x²)`. Stops when the mean
//!    log-likelihood per event changes by at most `tol` between iterations, or after
//!    `max_iter` M-steps. The returned log-likelihood is that of the returned model.
//! 5. The trial with the highest log-likelihood wins (earliest on ties).
//!
//! Differences from scikit-learn: `var_floor` is a floor (σ² = max(σ², floor)), where
//! sklearn's `reg_covar` is *added* to every variance; with the default 1e-6 and ln K
//! variances ~0.2 the difference is below 1e-5 relative. sklearn's default `tol` of
//! 1e-3 on the mean log-likelihood is far too loose for ln K mixtures: EM creeps along
//! flat ridges. Measured on the DOPC-like fixture (`gmm_2`): stopping at tol 1e-8 (334
//! iterations) leaves the outlier weight 1.9 % and its mean 0.015 away from the optimum;
//! at 1e-10 (522 iterations) they agree with sklearn to 0.005 % and 4e-5. The default
//! is therefore `tol` = 1e-10 with `max_iter` = 2000. The paper's 3-component mix needs
//! about 6000 iterations at 1e-10 (sklearn: 6049): raise `max_iter` for it and check
//! [`FitResult::converged`].

use super::{bic_from, Gmm, MixtureError, HALF_LN_2PI, MAX_COMPONENTS};
use crate::rng::Rng;

/// How many components to fit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Components {
    /// Exactly k (1 ≤ k ≤ [`MAX_COMPONENTS`]; reduced to the number of distinct values
    /// when that is smaller).
    Fixed(usize),
    /// The k in 1..=max with the lowest BIC (1 ≤ max ≤ [`MAX_COMPONENTS`]).
    Auto { max: usize },
}

/// Options of [`fit`]. Defaults: `Fixed(2)`, `n_init` 10, `max_iter` 2000, `tol` 1e-10
/// (change of the mean log-likelihood per event, in nats), `var_floor` 1e-6 (in x
/// units², i.e. (ln(N/m))²; like sklearn's `reg_covar`), `seed` 0.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FitOptions {
    pub components: Components,
    /// Number of initialisations, ≥ 1.
    pub n_init: usize,
    /// Maximum EM iterations (M-steps) per initialisation, ≥ 1.
    pub max_iter: usize,
    /// Convergence threshold on the change of the mean log-likelihood, finite, ≥ 0.
    pub tol: f64,
    /// Lower bound of every component variance (x units²), finite, > 0.
    pub var_floor: f64,
    pub seed: u64,
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions { components: Components::Fixed(2), n_init: 10, max_iter: 2000, tol: 1e-10, var_floor: 1e-6, seed: 0 }
    }
}

impl FitOptions {
    /// Checks every option's range.
    ///
    /// # Errors
    /// [`MixtureError::NoComponents`], [`MixtureError::TooManyComponents`] or
    /// [`MixtureError::InvalidOption`] naming the option.
    pub fn validate(&self) -> Result<(), MixtureError> {
        let k = match self.components {
            Components::Fixed(k) => k,
            Components::Auto { max } => max,
        };
        if k < 1 {
            return Err(MixtureError::NoComponents(k));
        }
        if k > MAX_COMPONENTS {
            return Err(MixtureError::TooManyComponents(k));
        }
        if self.n_init < 1 {
            return Err(MixtureError::InvalidOption { name: "n_init", value: self.n_init as f64, why: "must be at least 1" });
        }
        if self.max_iter < 1 {
            return Err(MixtureError::InvalidOption { name: "max_iter", value: self.max_iter as f64, why: "must be at least 1" });
        }
        if !(self.tol.is_finite() && self.tol >= 0.0) {
            return Err(MixtureError::InvalidOption { name: "tol", value: self.tol, why: "must be finite and ≥ 0" });
        }
        if !(self.var_floor.is_finite() && self.var_floor > 0.0) {
            return Err(MixtureError::InvalidOption { name: "var_floor", value: self.var_floor, why: "must be finite and > 0" });
        }
        Ok(())
    }
}

/// The result of [`fit`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FitResult {
    /// Components sorted by mean; index 0 is the outlier class.
    pub model: Gmm,
    /// Mean log-likelihood per event of `model` on the data (nats; x units).
    pub log_likelihood: f64,
    /// `−2·n·log_likelihood + (3k − 1)·ln n`.
    pub bic: f64,
    /// EM iterations (M-steps) of the winning initialisation.
    pub n_iter: usize,
    /// Whether the winning initialisation met `tol` within `max_iter`.
    pub converged: bool,
    pub n_events: usize,
    /// k asked for (`Fixed(k)`) or chosen by BIC before any reduction (`Auto`).
    pub requested_components: usize,
    /// For `Auto`: (k, BIC) of every candidate fitted; for `Fixed`: the one fit.
    pub bic_by_k: Vec<(usize, f64)>,
}

/// Fits a Gaussian mixture to `x` (x = ln K; any finite reals). See the module docs for
/// the algorithm.
///
/// # Errors
/// [`MixtureError::Empty`] for no events, [`MixtureError::NonFinite`] with the index of
/// the first NaN/±∞, and the option errors of [`FitOptions::validate`].
pub fn fit(x: &[f64], opts: &FitOptions) -> Result<FitResult, MixtureError> {
    opts.validate()?;
    if x.is_empty() {
        return Err(MixtureError::Empty);
    }
    if let Some((index, &value)) = x.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(MixtureError::NonFinite { index, value });
    }
    let data = Standardised::new(x, opts.var_floor);
    match opts.components {
        Components::Fixed(k) => {
            let mut r = data.fit_k(k, opts);
            r.bic_by_k = vec![(r.model.n_components(), r.bic)];
            Ok(r)
        }
        Components::Auto { max } => {
            let mut best: Option<FitResult> = None;
            let mut table = Vec::new();
            for k in 1..=max.min(data.n_distinct) {
                let r = data.fit_k(k, opts);
                table.push((k, r.bic));
                if best.as_ref().is_none_or(|b| r.bic < b.bic) {
                    best = Some(r);
                }
            }
            let mut b = best.expect("at least k = 1 is fitted");
            b.requested_components = b.model.n_components();
            b.bic_by_k = table;
            Ok(b)
        }
    }
}

/// Sorted, centred and scaled data.
struct Standardised {
    /// y = (x − centre)/scale, sorted ascending.
    y: Vec<f64>,
    centre: f64,
    scale: f64,
    /// var_floor in y units.
    floor: f64,
    n_distinct: usize,
}

impl Standardised {
    fn new(x: &[f64], var_floor: f64) -> Self {
        let mut s = x.to_vec();
        s.sort_by(f64::total_cmp);
        let n = s.len() as f64;
        // Two-pass mean with a correction term; the spread is measured relative to the
        // largest deviation so that neither step overflows for |x| up to f64::MAX/2.
        let m0 = s.iter().map(|v| v / n).sum::<f64>();
        let centre = m0 + s.iter().map(|v| (v - m0) / n).sum::<f64>();
        let dmax = s.iter().map(|v| (v - centre).abs()).fold(0.0, f64::max);
        let sd = if dmax > 0.0 && dmax.is_finite() {
            dmax * (s.iter().map(|v| ((v - centre) / dmax).powi(2)).sum::<f64>() / n).sqrt()
        } else {
            0.0
        };
        let scale = if sd > 0.0 && sd.is_finite() { sd } else { 1.0 };
        let n_distinct = 1 + s.windows(2).filter(|w| w[1] != w[0]).count();
        let y = s.iter().map(|v| (v - centre) / scale).collect();
        let floor = (var_floor / (scale * scale)).clamp(f64::MIN_POSITIVE, 1e200);
        Standardised { y, centre, scale, floor, n_distinct }
    }

    fn fit_k(&self, k_req: usize, opts: &FitOptions) -> FitResult {
        let k = k_req.min(self.n_distinct);
        let n = self.y.len();
        let mut rng = Rng::new(opts.seed);
        let mut resp = vec![0.0; n * k];
        let mut best: Option<(Params, f64, usize, bool)> = None;
        for trial in 0..opts.n_init {
            let init = if trial == 0 { self.init_quantile(k) } else { self.init_kmeanspp(k, &mut rng) };
            let (p, ll, it, conv) = self.em(init, opts, &mut resp);
            if best.as_ref().is_none_or(|b| ll > b.1) {
                best = Some((p, ll, it, conv));
            }
        }
        let (p, ll_y, n_iter, converged) = best.expect("n_init ≥ 1");
        let means = p.m[..k].iter().map(|m| self.centre + self.scale * m).collect();
        let sds = p.v[..k].iter().map(|v| self.scale * v.sqrt()).collect();
        let model = Gmm::new(p.w[..k].to_vec(), means, sds).expect("EM keeps weights > 0, sds > 0, means finite");
        // The density of x is that of y divided by the scale.
        let log_likelihood = ll_y - self.scale.ln();
        FitResult {
            bic: bic_from(log_likelihood, n, k),
            model,
            log_likelihood,
            n_iter,
            converged,
            n_events: n,
            requested_components: k_req,
            bic_by_k: Vec::new(),
        }
    }

    /// Weights, means, variances from a hard partition given by `label(i)`; an empty
    /// block keeps `centres[j]` with the variance of all data (1 in y units) and one
    /// event's weight.
    fn from_partition(&self, k: usize, label: impl Fn(usize) -> usize, centres: &[f64]) -> Params {
        let mut p = Params::default();
        let mut cnt = [0usize; MAX_COMPONENTS];
        for (i, &y) in self.y.iter().enumerate() {
            let j = label(i);
            cnt[j] += 1;
            p.m[j] += y;
        }
        for j in 0..k {
            if cnt[j] > 0 {
                p.m[j] /= cnt[j] as f64;
            } else {
                p.m[j] = centres[j];
            }
        }
        for (i, &y) in self.y.iter().enumerate() {
            let j = label(i);
            p.v[j] += (y - p.m[j]).powi(2);
        }
        for j in 0..k {
            p.v[j] = if cnt[j] > 0 { (p.v[j] / cnt[j] as f64).max(self.floor) } else { 1.0f64.max(self.floor) };
            p.w[j] = cnt[j].max(1) as f64;
        }
        let tw: f64 = p.w[..k].iter().sum();
        p.w[..k].iter_mut().for_each(|w| *w /= tw);
        p
    }

    /// Equal-count blocks of the sorted data.
    fn init_quantile(&self, k: usize) -> Params {
        let n = self.y.len();
        let c = [0.0; MAX_COMPONENTS];
        self.from_partition(k, |i| (i * k / n).min(k - 1), &c)
    }

    /// k-means++ seeding and Lloyd refinement.
    fn init_kmeanspp(&self, k: usize, rng: &mut Rng) -> Params {
        let n = self.y.len();
        let mut c = [0.0; MAX_COMPONENTS];
        c[0] = self.y[rng.below(n as u64) as usize];
        let mut d2: Vec<f64> = self.y.iter().map(|y| (y - c[0]).powi(2)).collect();
        for j in 1..k {
            let total: f64 = d2.iter().sum();
            let pick = if total > 0.0 {
                let u = rng.uniform() * total;
                let mut acc = 0.0;
                let mut idx = n - 1;
                for (i, d) in d2.iter().enumerate() {
                    acc += d;
                    if acc > u {
                        idx = i;
                        break;
                    }
                }
                idx
            } else {
                rng.below(n as u64) as usize
            };
            c[j] = self.y[pick];
            for (i, y) in self.y.iter().enumerate() {
                d2[i] = d2[i].min((y - c[j]).powi(2));
            }
        }
        let mut label = vec![0usize; n];
        for _round in 0..100 {
            let mut changed = false;
            for (i, &y) in self.y.iter().enumerate() {
                let mut bj = 0;
                for j in 1..k {
                    if (y - c[j]).abs() < (y - c[bj]).abs() {
                        bj = j;
                    }
                }
                if label[i] != bj {
                    label[i] = bj;
                    changed = true;
                }
            }
            let mut sum = [0.0; MAX_COMPONENTS];
            let mut cnt = [0usize; MAX_COMPONENTS];
            for (i, &y) in self.y.iter().enumerate() {
                sum[label[i]] += y;
                cnt[label[i]] += 1;
            }
            for j in 0..k {
                if cnt[j] > 0 {
                    c[j] = sum[j] / cnt[j] as f64;
                }
            }
            if !changed && _round > 0 {
                break;
            }
        }
        self.from_partition(k, |i| label[i], &c)
    }

    /// EM from `p`; returns the final parameters, their mean log-likelihood (y units),
    /// the number of M-steps and whether `tol` was met.
    fn em(&self, mut p: Params, opts: &FitOptions, resp: &mut [f64]) -> (Params, f64, usize, bool) {
        let k = resp.len() / self.y.len();
        let n = self.y.len() as f64;
        let mut prev: Option<f64> = None;
        let mut n_iter = 0;
        let mut c = [0.0; MAX_COMPONENTS];
        let mut inv_sd = [0.0; MAX_COMPONENTS];
        loop {
            // E-step: log-space responsibilities and the mean log-likelihood. In y units
            // |y| ≤ √n, and z² is capped at f64::MAX, so every term is finite.
            for j in 0..k {
                inv_sd[j] = 1.0 / p.v[j].sqrt();
                c[j] = p.w[j].ln() + inv_sd[j].ln() - HALF_LN_2PI;
            }
            let mut ll = 0.0;
            for (i, &y) in self.y.iter().enumerate() {
                let r = &mut resp[i * k..(i + 1) * k];
                let mut m = f64::NEG_INFINITY;
                for j in 0..k {
                    let z = (y - p.m[j]) * inv_sd[j];
                    r[j] = c[j] - 0.5 * (z * z).min(f64::MAX);
                    m = m.max(r[j]);
                }
                let mut s = 0.0;
                for t in r.iter_mut() {
                    *t = (*t - m).exp();
                    s += *t;
                }
                ll += m + s.ln();
                let inv = 1.0 / s;
                r.iter_mut().for_each(|t| *t *= inv);
            }
            let ll = ll / n;
            if let Some(pr) = prev {
                if (ll - pr).abs() <= opts.tol {
                    return (p, ll, n_iter, true);
                }
            }
            if n_iter >= opts.max_iter {
                return (p, ll, n_iter, false);
            }
            // M-step.
            let mut nk = [10.0 * f64::EPSILON; MAX_COMPONENTS];
            let mut s1 = [0.0; MAX_COMPONENTS];
            for (i, &y) in self.y.iter().enumerate() {
                for j in 0..k {
                    let r = resp[i * k + j];
                    nk[j] += r;
                    s1[j] += r * y;
                }
            }
            for j in 0..k {
                p.m[j] = s1[j] / nk[j];
            }
            let mut s2 = [0.0; MAX_COMPONENTS];
            for (i, &y) in self.y.iter().enumerate() {
                for j in 0..k {
                    s2[j] += resp[i * k + j] * (y - p.m[j]).powi(2);
                }
            }
            let tn: f64 = nk[..k].iter().sum();
            for j in 0..k {
                p.v[j] = (s2[j] / nk[j]).max(self.floor);
                p.w[j] = nk[j] / tn;
            }
            n_iter += 1;
            prev = Some(ll);
        }
    }
}

/// EM parameters in y units (weights, means, variances).
#[derive(Debug, Clone, Copy, Default)]
struct Params {
    w: [f64; MAX_COMPONENTS],
    m: [f64; MAX_COMPONENTS],
    v: [f64; MAX_COMPONENTS],
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;
    use proptest::prelude::*;

    #[derive(serde::Deserialize)]
    struct Fixture {
        k: usize,
        x: Vec<f64>,
        weights: Vec<f64>,
        means: Vec<f64>,
        sds: Vec<f64>,
        mean_log_likelihood: f64,
        bic: f64,
    }

    fn load(name: &str) -> Fixture {
        let p = format!("{}/tests/fixtures/{name}", env!("CARGO_MANIFEST_DIR"));
        serde_json::from_str(&std::fs::read_to_string(&p).expect("fixture")).expect("fixture json")
    }

    /// Tolerances: weights and sds within 1 % relative; means (of ln K, which may be
    /// near 0) within 0.01·max(1, |mean|) absolute; log-likelihood at least sklearn's
    /// − 1e-6 (both maximise the same likelihood; ours may be higher).
    fn check_against_sklearn(name: &str, opts: FitOptions) -> FitResult {
        let f = load(name);
        let r = fit(&f.x, &FitOptions { components: Components::Fixed(f.k), ..opts }).unwrap();
        let g = &r.model;
        eprintln!(
            "{name}: ours w {:?} m {:?} s {:?} ll {} (iter {}, conv {}); sklearn w {:?} m {:?} s {:?} ll {}",
            g.weights(), g.means(), g.sds(), r.log_likelihood, r.n_iter, r.converged, f.weights, f.means, f.sds, f.mean_log_likelihood
        );
        assert_eq!(g.n_components(), f.k);
        for j in 0..f.k {
            assert!((g.weights()[j] / f.weights[j] - 1.0).abs() < 0.01, "{name} weight {j}");
            assert!((g.sds()[j] / f.sds[j] - 1.0).abs() < 0.01, "{name} sd {j}");
            assert!((g.means()[j] - f.means[j]).abs() < 0.01 * f.means[j].abs().max(1.0), "{name} mean {j}");
        }
        assert!(r.log_likelihood >= f.mean_log_likelihood - 1e-6, "{name}: ll {} < sklearn {}", r.log_likelihood, f.mean_log_likelihood);
        // BIC is the same formula as sklearn's: it follows from the likelihoods.
        assert!((r.bic - f.bic).abs() <= 2.0 * f.x.len() as f64 * 1e-6 + 1e-6 * f.bic.abs() || r.bic < f.bic, "{name} bic {} vs {}", r.bic, f.bic);
        // The model's own log-likelihood agrees with the reported one.
        assert!((g.mean_log_likelihood(&f.x).unwrap() - r.log_likelihood).abs() < 1e-10);
        r
    }

    #[test]
    fn mixture_matches_sklearn_two_components() {
        let r = check_against_sklearn("gmm_2.json", FitOptions::default());
        assert!(r.converged);
    }

    #[test]
    fn mixture_matches_sklearn_three_components() {
        // The 3-component likelihood is flat along a ridge (sklearn: 6049 iterations at
        // tol 1e-10; here about 5950), so max_iter is raised. Three initialisations keep
        // the debug-build test short; all ten reach the same optimum (ll within 1e-11).
        let r = check_against_sklearn("gmm_3.json", FitOptions { max_iter: 20_000, n_init: 3, ..FitOptions::default() });
        assert!(r.converged);
    }

    #[test]
    fn auto_picks_by_bic() {
        let f = load("gmm_2.json");
        // Two initialisations and 300 iterations keep the debug-build test short; the
        // assertions are about the selection, not the optimum.
        let r = fit(&f.x, &FitOptions { components: Components::Auto { max: 4 }, n_init: 2, max_iter: 300, ..FitOptions::default() }).unwrap();
        assert_eq!(r.bic_by_k.len(), 4);
        let min = r.bic_by_k.iter().map(|b| b.1).fold(f64::INFINITY, f64::min);
        assert_eq!(r.bic, min);
        // Each candidate's BIC is its own model's BIC on the data.
        assert!((r.model.bic(&f.x) - r.bic).abs() < 1e-6 * r.bic.abs());
        // Single Gaussian closed form: ML mean and (population) sd.
        let n = f.x.len() as f64;
        let m = f.x.iter().sum::<f64>() / n;
        let s = (f.x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / n).sqrt();
        let r1 = fit(&f.x, &FitOptions { components: Components::Fixed(1), ..FitOptions::default() }).unwrap();
        assert!((r1.model.means()[0] - m).abs() < 1e-12 && (r1.model.sds()[0] / s - 1.0).abs() < 1e-12);
        let ll1 = -0.5 * (2.0 * std::f64::consts::PI * s * s).ln() - 0.5;
        assert!((r1.log_likelihood - ll1).abs() < 1e-12);
        assert!((r.bic_by_k[0].1 - (-2.0 * n * ll1 + 2.0 * n.ln())).abs() < 1e-6);
    }

    #[test]
    fn errors() {
        let o = FitOptions::default();
        assert_eq!(fit(&[], &o), Err(MixtureError::Empty));
        assert_eq!(fit(&[1.0, 2.0, f64::NAN, 3.0], &o).unwrap_err().to_string(), "value at index 2 is not finite (NaN)");
        assert!(matches!(fit(&[1.0, f64::INFINITY], &o), Err(MixtureError::NonFinite { index: 1, .. })));
        assert_eq!(fit(&[1.0], &FitOptions { components: Components::Fixed(0), ..o }), Err(MixtureError::NoComponents(0)));
        assert_eq!(fit(&[1.0], &FitOptions { components: Components::Auto { max: 0 }, ..o }), Err(MixtureError::NoComponents(0)));
        assert_eq!(fit(&[1.0], &FitOptions { components: Components::Fixed(9), ..o }), Err(MixtureError::TooManyComponents(9)));
        assert!(matches!(fit(&[1.0], &FitOptions { var_floor: 0.0, ..o }), Err(MixtureError::InvalidOption { name: "var_floor", .. })));
        assert!(matches!(fit(&[1.0], &FitOptions { tol: f64::NAN, ..o }), Err(MixtureError::InvalidOption { name: "tol", .. })));
        assert!(matches!(fit(&[1.0], &FitOptions { n_init: 0, ..o }), Err(MixtureError::InvalidOption { name: "n_init", .. })));
        assert!(matches!(fit(&[1.0], &FitOptions { max_iter: 0, ..o }), Err(MixtureError::InvalidOption { name: "max_iter", .. })));
    }

    fn finite(r: &FitResult) -> bool {
        let g = &r.model;
        r.log_likelihood.is_finite()
            && r.bic.is_finite()
            && g.weights().iter().chain(g.means()).chain(g.sds()).all(|v| v.is_finite())
            && g.sds().iter().all(|s| *s > 0.0)
    }

    #[test]
    fn degenerate_inputs() {
        let o = FitOptions { components: Components::Fixed(3), ..FitOptions::default() };
        // All identical: one component at the value, sd at the floor.
        let r = fit(&[0.5; 100], &o).unwrap();
        assert!(finite(&r));
        assert_eq!(r.model.n_components(), 1);
        assert_eq!(r.requested_components, 3);
        assert_eq!(r.model.means()[0], 0.5);
        assert!((r.model.sds()[0] - 1e-3).abs() < 1e-15, "sd = sqrt(var_floor)");
        // Single event.
        let r = fit(&[-1.7], &o).unwrap();
        assert!(finite(&r) && r.model.n_components() == 1 && r.model.means()[0] == -1.7);
        // More components than distinct values: reduced to 2, at the two values.
        let x: Vec<f64> = (0..50).map(|i| if i % 3 == 0 { 1.0 } else { 2.0 }).collect();
        let r = fit(&x, &FitOptions { components: Components::Fixed(5), ..FitOptions::default() }).unwrap();
        assert!(finite(&r));
        assert_eq!(r.model.n_components(), 2);
        assert!((r.model.means()[0] - 1.0).abs() < 1e-9 && (r.model.means()[1] - 2.0).abs() < 1e-9);
        assert!((r.model.weights()[0] - 17.0 / 50.0).abs() < 1e-9);
        // Auto never asks for more than the distinct values.
        let r = fit(&[3.0, 3.0, 4.0], &FitOptions { components: Components::Auto { max: 4 }, ..FitOptions::default() }).unwrap();
        assert!(finite(&r) && r.bic_by_k.len() == 2);
    }

    /// x = 1e6 + 1e-4·z: without centring, x² sums lose every digit of the spread.
    #[test]
    fn huge_offset_tiny_spread() {
        let mut rng = Rng::new(5);
        let z: Vec<f64> = (0..1000).map(|i| if i % 2 == 0 { rng.normal() - 4.0 } else { rng.normal() + 4.0 }).collect();
        let x: Vec<f64> = z.iter().map(|v| 1e6 + 1e-4 * v).collect();
        let o = FitOptions { var_floor: 1e-20, ..FitOptions::default() };
        let rz = fit(&z, &o).unwrap();
        let rx = fit(&x, &o).unwrap();
        assert!(finite(&rx));
        for j in 0..2 {
            assert!(((rx.model.means()[j] - 1e6) / 1e-4 - rz.model.means()[j]).abs() < 1e-4, "mean {j}");
            assert!((rx.model.sds()[j] / 1e-4 / rz.model.sds()[j] - 1.0).abs() < 1e-6, "sd {j}");
            assert!((rx.model.weights()[j] - rz.model.weights()[j]).abs() < 1e-9);
        }
        // ll shifts by −ln(1e-4) exactly: the density of x is that of z over 1e-4.
        assert!((rx.log_likelihood - (rz.log_likelihood - 1e-4f64.ln())).abs() < 1e-6);
        // With the default floor (1e-6 in x units²) the floor wins, and nothing is NaN.
        let rd = fit(&x, &FitOptions::default()).unwrap();
        assert!(finite(&rd));
        assert!(rd.model.sds().iter().all(|s| *s >= 1e-3 * (1.0 - 1e-12)));
    }

    fn sample(seed: u64, n: usize) -> Vec<f64> {
        let mut r = Rng::new(seed);
        (0..n).map(|_| if r.uniform() < 0.3 { -2.5 + 0.5 * r.normal() } else { -1.5 + 0.45 * r.normal() }).collect()
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]

        /// Shuffled input: the same fit (bit for bit: the data are sorted first).
        #[test]
        fn order_invariance(seed in 0u64..1000, n in 5usize..300, shuffle_seed in 0u64..1000) {
            let x = sample(seed, n);
            let mut y = x.clone();
            let mut r = Rng::new(shuffle_seed);
            for i in (1..y.len()).rev() {
                let j = r.below(i as u64 + 1) as usize;
                y.swap(i, j);
            }
            let o = FitOptions { n_init: 3, ..FitOptions::default() };
            let a = fit(&x, &o).unwrap();
            let b = fit(&y, &o).unwrap();
            prop_assert_eq!(a.model, b.model);
            prop_assert_eq!(a.log_likelihood, b.log_likelihood);
        }

        /// x → a·x + b: means move, sds scale, weights stay, ll shifts by −ln a.
        #[test]
        fn affine_equivariance(seed in 0u64..1000, n in 20usize..300, a in 0.01f64..100.0, b in -1e3f64..1e3) {
            let x = sample(seed, n);
            let y: Vec<f64> = x.iter().map(|v| a * v + b).collect();
            // Floor scaled too, so that it binds (or not) alike.
            let o = FitOptions { n_init: 3, var_floor: 1e-12, ..FitOptions::default() };
            let fx = fit(&x, &o).unwrap();
            let fy = fit(&y, &FitOptions { var_floor: 1e-12 * a * a, ..o }).unwrap();
            prop_assert_eq!(fx.model.n_components(), fy.model.n_components());
            for j in 0..fx.model.n_components() {
                let tol = 1e-6 * (1.0 + b.abs() / a);
                prop_assert!(((fy.model.means()[j] - b) / a - fx.model.means()[j]).abs() < tol);
                prop_assert!((fy.model.sds()[j] / a / fx.model.sds()[j] - 1.0).abs() < 1e-6);
                prop_assert!((fy.model.weights()[j] - fx.model.weights()[j]).abs() < 1e-6);
            }
            prop_assert!((fy.log_likelihood - (fx.log_likelihood - a.ln())).abs() < 1e-6);
        }

        /// Any finite data, with duplicates: finite fit, posteriors sum to 1.
        #[test]
        fn no_nan_and_posteriors_sum_to_one(
            v in prop::collection::vec(prop_oneof![-1e6f64..1e6, Just(0.0), Just(1.0), -1e-9f64..1e-9], 1..60),
            k in 1usize..5, probe in prop::num::f64::NORMAL,
        ) {
            let r = fit(&v, &FitOptions { components: Components::Fixed(k), n_init: 3, max_iter: 200, ..FitOptions::default() }).unwrap();
            prop_assert!(finite(&r));
            let mut post = [0.0; MAX_COMPONENTS];
            for &x in v.iter().chain([probe, 1e300, -1e300].iter()) {
                let arg = r.model.posteriors(x, &mut post);
                let s: f64 = post[..r.model.n_components()].iter().sum();
                prop_assert!((s - 1.0).abs() < 1e-12);
                prop_assert!(post.iter().all(|p| p.is_finite()));
                prop_assert!(arg < r.model.n_components());
                prop_assert!(r.model.log_pdf(x).is_finite());
            }
        }
    }
}
