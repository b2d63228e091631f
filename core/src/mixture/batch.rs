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
//!    rounds; in 1-D each cell is an interval of the sorted data, found by binary
//!    search, with block sums from prefix sums). Initial weights, means and variances
//!    come from the hard partition.
//! 4. EM with a log-space E-step (log-sum-exp) and the M-step
//!    `Nⱼ = Σᵢ rᵢⱼ + 10·ε`, `wⱼ = Nⱼ/ΣN`, `μⱼ = Σᵢ rᵢⱼ·yᵢ/Nⱼ`,
//!    `σⱼ² = max(Σᵢ rᵢⱼ·(yᵢ − μⱼ)²/Nⱼ, var_floor/s_x²)` (one sweep: shifted sums about
//!    the old means), **accelerated by SQUAREM** (Varadhan & Roland 2008, Scand. J.
//!    Stat. 35:335, scheme S3): from θ₀ two EM maps give θ₁ = F(θ₀), θ₂ = F(θ₁);
//!    with r = θ₁ − θ₀, v = θ₂ − 2θ₁ + θ₀ and α = clamp(‖r‖/‖v‖, 1, α_max) the point
//!    θ₀ + 2αr + α²v is taken (coordinates ln wⱼ, μⱼ, ln σⱼ²; weights renormalised,
//!    variances floored) when its log-likelihood is not below that of θ₁ (minus 1e-12,
//!    so that rounding cannot flip the choice), else the plain step θ₂ (monotonicity
//!    safeguard); α_max starts at 1 and is ×4 after a full step, ÷4 after a rejected
//!    one. Stops when one plain EM step θ₀ → θ₁ changes the mean log-likelihood per
//!    event by at most `tol`, or after `max_iter` passes (one E-step and its M-step
//!    each; [`FitResult::n_iter`] counts them). On the exact data the run then goes on
//!    until that step also moves no coordinate by more than 1e-10 (at most doubling
//!    the passes): along a flat ridge a stop at `tol` alone leaves the parameters
//!    wherever the accelerated iterates were (1e-5 apart for rounding-level changes of
//!    the input), which broke affine equivariance. [`FitResult::converged`] means
//!    "`tol` met". The returned log-likelihood is that of the returned model.
//! 5. **Binned multi-start, exact polish.** EM acts on groups of events (count c,
//!    mean, within-group sum of squares, mean error variance): the exact groups merge
//!    only identical values, so EM on them is EM on the events. When the data are
//!    large (groups of consecutive sorted values spanning s_x/128 are at most a
//!    quarter of the exact groups: a few hundred to two thousand bins for ln K), the
//!    `n_init` starts run on those bins, whose M-step uses the exact within-bin
//!    moments (only the responsibilities are constant within a bin), to
//!    max(`tol`, 1e-8); the best two distinct bin optima (within 1e-3 nats of the best)
//!    are then run on the exact data to `tol`. Otherwise every start runs on the
//!    exact data. The trial with the highest exact log-likelihood wins (earliest on
//!    ties).
//!
//! Same optimum as plain EM: the original implementation (plain EM from every start)
//! is kept as the tests' reference (`fit_reference`, `#[cfg(test)]`). On the flat
//! 3-component ridge 0.04·N(−2.9, 0.55) + 0.48·N(−1.5, 0.3) + 0.48·N(1.0, 0.6),
//! 20 000 values, 10 starts, seeds 1-3: mean log-likelihood higher than the
//! reference's converged one by 2.5e-10, 1.5e-10, 4.9e-10 (the accelerated EM stops
//! nearer the optimum). Release build, this 2-core machine **shared with other builds
//! (load average 5-6)**, `examples/em_timing.rs`, options of `analyze`
//! (`Fixed(3)`, defaults), best of 5:
//!
//! | data | before (plain EM) | after |
//! |---|---|---|
//! | ridge, n = 5 000 | 4 690 ms | 74 ms |
//! | ridge, n = 20 000 | 22 600 ms | 95 ms |
//! | ln K of a 20 000-event `mixed` scene (17 728 values) | 20 400 ms | 136 ms |
//! | same with errors ([`fit_xd`], eᵢ ~ U[0, 0.1]), ridge n = 20 000 | — | 301 ms |
//!
//! (The "before" rows were measured at f0e4637, the 20 000-value ones while a release
//! build of this change used one core.) `guvsort analyze` of that 20 000-event file,
//! `--components 3 --json`: 10.5 s before, 2.3 s after (same load; identical class
//! counts, log-likelihood 5.9e-10 higher); the rest of its time is not the mixture.
//! scikit-learn 1.9.1 `GaussianMixture(3, tol=1e-10, max_iter=2000, n_init=10)` on the
//! same 5 000 ridge values (`scripts/bench_sklearn_em.py`, same load): 132 s, mean
//! log-likelihood −1.3652554415 (this fit: −1.3652554411); at its default tol 1e-3:
//! 0.79 s and −1.3653291808, another decomposition (outlier weight 0.043, mean −2.89).
//! Where the time
//! went before: starts that end in an inferior decomposition (4 of 10 here) crept for
//! 300-800 EM iterations, each a pass over all events. Now those passes run on bins
//! (1-2 % of the cost of a pass over 20 000 events) and SQUAREM cuts the count
//! (e.g. 74 → 4 polish passes for the winning start).
//!
//! Differences from scikit-learn: `var_floor` is a floor (σ² = max(σ², floor)), where
//! sklearn's `reg_covar` is *added* to every variance; with the default 1e-6 and ln K
//! variances ~0.2 the difference is below 1e-5 relative. sklearn's default `tol` of
//! 1e-3 on the mean log-likelihood is far too loose for ln K mixtures: EM creeps along
//! flat ridges. Measured on the DOPC-like fixture (`gmm_2`): stopping at tol 1e-8 (334
//! iterations) leaves the outlier weight 1.9 % and its mean 0.015 away from the optimum;
//! at 1e-10 (522 iterations) they agree with sklearn to 0.005 % and 4e-5. The default
//! is therefore `tol` = 1e-10 with `max_iter` = 2000. The paper's 3-component mix needs
//! about 6000 plain EM iterations at 1e-10 (sklearn: 6049); with SQUAREM the fixture
//! `gmm_3` converges within the default `max_iter` (1210 passes for the winning start,
//! binned and exact together). Check [`FitResult::converged`].
//!
//! # Deconvolved mixture ([`fit_xd`], [`refine`])
//! "Extreme deconvolution" (Bovy, Hogg & Roweis 2011, Ann. Appl. Stat. 5:657) in 1-D:
//! event i with known error variance eᵢ contributes N(xᵢ; μⱼ, σⱼ² + eᵢ). E-step
//! qᵢⱼ ∝ wⱼ N(xᵢ; μⱼ, Tᵢⱼ), Tᵢⱼ = σⱼ² + eᵢ; M-step with bᵢⱼ = μⱼ + σⱼ²(xᵢ − μⱼ)/Tᵢⱼ,
//! Bᵢⱼ = σⱼ² − σⱼ⁴/Tᵢⱼ: wⱼ = Σᵢqᵢⱼ/n, μⱼ = Σqᵢⱼbᵢⱼ/Σqᵢⱼ,
//! σⱼ² = max(Σqᵢⱼ[(μⱼ − bᵢⱼ)² + Bᵢⱼ]/Σqᵢⱼ, floor). With every eᵢ = 0 it is plain EM,
//! and the code computes exactly the same numbers (σ²/σ² = 1, σ²·0 = 0). The errors
//! are standardised with the data (eᵢ/s_x²); the bins of the multi-start carry the
//! mean error variance of their events (an approximation the exact polish removes);
//! events are sorted by (x, e).
//!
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
        FitOptions {
            components: Components::Fixed(2),
            n_init: 10,
            max_iter: 2000,
            tol: 1e-10,
            var_floor: 1e-6,
            seed: 0,
        }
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
            return Err(MixtureError::InvalidOption {
                name: "n_init",
                value: self.n_init as f64,
                why: "must be at least 1",
            });
        }
        if self.max_iter < 1 {
            return Err(MixtureError::InvalidOption {
                name: "max_iter",
                value: self.max_iter as f64,
                why: "must be at least 1",
            });
        }
        if !(self.tol.is_finite() && self.tol >= 0.0) {
            return Err(MixtureError::InvalidOption {
                name: "tol",
                value: self.tol,
                why: "must be finite and ≥ 0",
            });
        }
        if !(self.var_floor.is_finite() && self.var_floor > 0.0) {
            return Err(MixtureError::InvalidOption {
                name: "var_floor",
                value: self.var_floor,
                why: "must be finite and > 0",
            });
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
    fit_with(x, None, opts, &Tuning::DEFAULT)
}

/// Fits a **deconvolved** Gaussian mixture ("extreme deconvolution", Bovy, Hogg &
/// Roweis 2011, 1-D) to `x` (x = ln K, any finite reals) where event i carries a known
/// measurement-error variance `err_var[i]` ≥ 0 (x units², i.e. (ln(N/m))²): event i
/// contributes N(xᵢ; μⱼ, σⱼ² + eᵢ), so the components describe the population and not
/// the measurement. Same initialisations, multi-start, BIC selection and
/// standardisation as [`fit`] (the errors are scaled by 1/s_x²); with every eᵢ = 0 it
/// is exactly [`fit`]. `model` holds the deconvolved components (σⱼ without the
/// errors), sorted by mean; `log_likelihood` and `bic` are those of the deconvolved
/// model, `(1/n)·Σᵢ ln Σⱼ wⱼ N(xᵢ; μⱼ, σⱼ² + eᵢ)` (see [`Gmm::mean_log_likelihood_xd`]).
///
/// Not what `analyze` uses for the deconvolved model: with eᵢ propagated from each
/// event's own noisy D (eᵢ = (b·s/Dᵢ)²) the stiff events that scattered to small D get
/// the largest errors and the least weight, which biases a stiff population's mean
/// low (−28 % in K on simulated SM/Chol-like events); [`super::deconv`] keeps the
/// error in D instead. This x-space form is right where the errors are known in x.
///
/// # Errors
/// As [`fit`], and [`MixtureError::LengthMismatch`] when the slices differ in length,
/// [`MixtureError::InvalidErrorVariance`] with the index of the first eᵢ that is not
/// finite and ≥ 0.
pub fn fit_xd(x: &[f64], err_var: &[f64], opts: &FitOptions) -> Result<FitResult, MixtureError> {
    fit_with(x, Some(err_var), opts, &Tuning::DEFAULT)
}

/// EM started from `start` only (no multi-start, no BIC, `opts.components`, `n_init`
/// and `seed` unused), run to the local optimum near it: plain EM when `err_var` is
/// `None`, else the deconvolved EM of [`fit_xd`] (`err_var` in x units²). Uses
/// `max_iter`, `tol` and `var_floor` of `opts` like [`fit`]. The returned `model`
/// keeps the **start's component order** ([`Gmm::new_labelled`]): component j of the
/// result is the continuation of component j of `start`. For the live sorter, which
/// compares "the local optimum near the current model" with the multi-start optimum on
/// the same events.
///
/// # Errors
/// As [`fit_xd`] (or [`fit`] without errors).
pub fn refine(
    x: &[f64],
    err_var: Option<&[f64]>,
    start: &Gmm,
    opts: &FitOptions,
) -> Result<FitResult, MixtureError> {
    let data = Standardised::checked(x, err_var, opts)?;
    let k = start.n_components();
    let mut p = Params::default();
    let bound = data.mean_bound();
    for j in 0..k {
        p.w[j] = start.weights()[j];
        p.m[j] = ((start.means()[j] - data.centre) / data.scale).clamp(-bound, bound);
        let s = start.sds()[j] / data.scale;
        p.v[j] = (s * s).clamp(data.floor, 1e200);
    }
    let exact = Groups::exact(&data);
    let run = exact.em(p, k, data.floor, opts, true);
    let mut r = data.result(&run, k, k, true);
    r.bic_by_k = vec![(k, r.bic)];
    Ok(r)
}

/// Internal knobs of the fast multi-start (see the module docs); tests use other
/// values to exercise the binned phase on small data.
#[derive(Debug, Clone, Copy)]
struct Tuning {
    /// Width of a bin of the multi-start phase, in units of s_x.
    bin_width: f64,
    /// The binned phase is used only when it has at most 1/`min_compression` as many
    /// groups as the exact data.
    min_compression: f64,
    /// At most this many distinct binned optima are polished on the exact data...
    n_polish: usize,
    /// ... and only those within this much (nats per event) of the best binned one.
    polish_margin: f64,
    /// The binned phase stops at max(`tol`, this): the polish on the exact data goes
    /// on to `tol` from there.
    binned_tol: f64,
}

impl Tuning {
    const DEFAULT: Tuning = Tuning {
        bin_width: 1.0 / 128.0,
        min_compression: 4.0,
        n_polish: 2,
        polish_margin: 1e-3,
        binned_tol: 1e-8,
    };
}

fn fit_with(
    x: &[f64],
    err_var: Option<&[f64]>,
    opts: &FitOptions,
    tuning: &Tuning,
) -> Result<FitResult, MixtureError> {
    let data = Standardised::checked(x, err_var, opts)?;
    match opts.components {
        Components::Fixed(k) => {
            let mut r = data.fit_k(k, opts, tuning);
            r.bic_by_k = vec![(r.model.n_components(), r.bic)];
            Ok(r)
        }
        Components::Auto { max } => {
            let mut best: Option<FitResult> = None;
            let mut table = Vec::new();
            for k in 1..=max.min(data.n_distinct) {
                let r = data.fit_k(k, opts, tuning);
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
    /// y = (x − centre)/scale, sorted ascending (pairs (y, e) sorted lexicographically).
    y: Vec<f64>,
    /// Error variances in y units (e/scale², at most 1e300), in the order of `y`;
    /// `None` for the plain mixture.
    e: Option<Vec<f64>>,
    centre: f64,
    scale: f64,
    /// var_floor in y units.
    floor: f64,
    n_distinct: usize,
    /// prefix[i] = Σ_{t<i} y[t] (for the 1-D k-means).
    prefix: Vec<f64>,
}

impl Standardised {
    /// Validates options and input, then standardises.
    fn checked(
        x: &[f64],
        err_var: Option<&[f64]>,
        opts: &FitOptions,
    ) -> Result<Standardised, MixtureError> {
        opts.validate()?;
        if let Some(e) = err_var {
            if e.len() != x.len() {
                return Err(MixtureError::LengthMismatch {
                    x: x.len(),
                    err_var: e.len(),
                });
            }
        }
        if x.is_empty() {
            return Err(MixtureError::Empty);
        }
        if let Some((index, &value)) = x.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(MixtureError::NonFinite { index, value });
        }
        if let Some((index, &value)) = err_var
            .into_iter()
            .flatten()
            .enumerate()
            .find(|(_, v)| !(v.is_finite() && **v >= 0.0))
        {
            return Err(MixtureError::InvalidErrorVariance { index, value });
        }
        Ok(Standardised::new(x, err_var, opts.var_floor))
    }

    fn new(x: &[f64], err_var: Option<&[f64]>, var_floor: f64) -> Self {
        let (s, e_raw) = match err_var {
            None => {
                let mut s = x.to_vec();
                s.sort_by(f64::total_cmp);
                (s, None)
            }
            Some(e) => {
                let mut pairs: Vec<(f64, f64)> = x.iter().copied().zip(e.iter().copied()).collect();
                pairs.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
                let (s, e): (Vec<f64>, Vec<f64>) = pairs.into_iter().unzip();
                (s, Some(e))
            }
        };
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
        let y: Vec<f64> = s.iter().map(|v| (v - centre) / scale).collect();
        let prefix = std::iter::once(0.0)
            .chain(y.iter().scan(0.0, |acc, v| {
                *acc += v;
                Some(*acc)
            }))
            .collect();
        let floor = (var_floor / (scale * scale)).clamp(f64::MIN_POSITIVE, 1e200);
        let e = e_raw.map(|e| e.iter().map(|v| (v / scale / scale).min(1e300)).collect());
        Standardised {
            y,
            e,
            centre,
            scale,
            floor,
            n_distinct,
            prefix,
        }
    }

    /// Largest |mean| (y units) an extrapolated or given start may have: beyond the
    /// data's span on either side no EM step would put it.
    fn mean_bound(&self) -> f64 {
        let (lo, hi) = (self.y[0], self.y[self.y.len() - 1]);
        2.0 * (hi - lo) + lo.abs().max(hi.abs()) + 1.0
    }

    /// Maps an EM run (y units) back to x units.
    fn result(&self, run: &Run, k: usize, k_req: usize, labelled: bool) -> FitResult {
        let w = run.p.w[..k].to_vec();
        let means = run.p.m[..k]
            .iter()
            .map(|m| self.centre + self.scale * m)
            .collect();
        let sds = run.p.v[..k].iter().map(|v| self.scale * v.sqrt()).collect();
        let model = if labelled {
            Gmm::new_labelled(w, means, sds)
        } else {
            Gmm::new(w, means, sds)
        };
        let model = model.expect("EM keeps weights > 0, sds > 0, means finite");
        // The density of x is that of y divided by the scale.
        let log_likelihood = run.ll - self.scale.ln();
        let n = self.y.len();
        FitResult {
            bic: bic_from(log_likelihood, n, k),
            model,
            log_likelihood,
            n_iter: run.n_iter,
            converged: run.converged,
            n_events: n,
            requested_components: k_req,
            bic_by_k: Vec::new(),
        }
    }

    fn fit_k(&self, k_req: usize, opts: &FitOptions, tuning: &Tuning) -> FitResult {
        let k = k_req.min(self.n_distinct);
        let exact = Groups::exact(self);
        let binned = Some(Groups::binned(self, tuning.bin_width))
            .filter(|b| b.len() as f64 * tuning.min_compression <= exact.len() as f64);
        let first = binned.as_ref().unwrap_or(&exact);
        let first_opts = if binned.is_some() {
            FitOptions {
                tol: opts.tol.max(tuning.binned_tol),
                ..*opts
            }
        } else {
            *opts
        };
        let mut rng = Rng::new(opts.seed);
        let mut runs = Vec::with_capacity(opts.n_init);
        for trial in 0..opts.n_init {
            let init = if trial == 0 {
                self.init_quantile(k)
            } else {
                self.init_kmeanspp(k, &mut rng)
            };
            runs.push(first.em(init, k, self.floor, &first_opts, binned.is_none()));
        }
        let mut best: Option<Run> = None;
        if binned.is_none() {
            for r in runs {
                if best.as_ref().is_none_or(|b| r.ll > b.ll) {
                    best = Some(r);
                }
            }
        } else {
            // Rank the binned optima (stable: earlier trial first on ties), polish the
            // best few distinct ones on the exact data.
            let mut order: Vec<usize> = (0..runs.len()).collect();
            order.sort_by(|&a, &b| runs[b].ll.total_cmp(&runs[a].ll));
            let top = runs[order[0]].ll;
            let mut chosen: Vec<usize> = Vec::new();
            for &i in &order {
                if chosen.len() >= tuning.n_polish || runs[i].ll < top - tuning.polish_margin {
                    break;
                }
                if !chosen
                    .iter()
                    .any(|&c| same_optimum(&runs[c].p, &runs[i].p, k))
                {
                    chosen.push(i);
                }
            }
            for &i in &chosen {
                let mut r = exact.em(runs[i].p, k, self.floor, opts, true);
                r.n_iter += runs[i].n_iter;
                if best.as_ref().is_none_or(|b| r.ll > b.ll) {
                    best = Some(r);
                }
            }
        }
        self.result(&best.expect("n_init ≥ 1"), k, k_req, false)
    }

    /// Weights, means, variances from a hard partition given by `label(i)`; an empty
    /// block keeps `centres[j]` with the variance of all data (1 in y units) and one
    /// event's weight.
    fn params_from_partition(
        &self,
        k: usize,
        label: impl Fn(usize) -> usize,
        centres: &[f64],
    ) -> Params {
        let mut p = Params::default();
        let mut cnt = [0usize; MAX_COMPONENTS];
        for (i, &y) in self.y.iter().enumerate() {
            let j = label(i);
            cnt[j] += 1;
            p.m[j] += y;
        }
        for (j, &n) in cnt[..k].iter().enumerate() {
            if n > 0 {
                p.m[j] /= n as f64;
            } else {
                p.m[j] = centres[j];
            }
        }
        for (i, &y) in self.y.iter().enumerate() {
            let j = label(i);
            p.v[j] += (y - p.m[j]).powi(2);
        }
        for (j, &n) in cnt[..k].iter().enumerate() {
            p.v[j] = if n > 0 {
                (p.v[j] / n as f64).max(self.floor)
            } else {
                1.0f64.max(self.floor)
            };
            p.w[j] = n.max(1) as f64;
        }
        let tw: f64 = p.w[..k].iter().sum();
        p.w[..k].iter_mut().for_each(|w| *w /= tw);
        p
    }

    /// Equal-count blocks of the sorted data.
    fn init_quantile(&self, k: usize) -> Params {
        let n = self.y.len();
        let c = [0.0; MAX_COMPONENTS];
        self.params_from_partition(k, |i| (i * k / n).min(k - 1), &c)
    }

    /// k-means++ seeding and Lloyd refinement.
    fn init_kmeanspp(&self, k: usize, rng: &mut Rng) -> Params {
        let n = self.y.len();
        let mut c = [0.0; MAX_COMPONENTS];
        c[0] = self.y[rng.below(n as u64) as usize];
        let mut d2: Vec<f64> = self.y.iter().map(|y| (y - c[0]).powi(2)).collect();
        for cj in &mut c[1..k] {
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
            *cj = self.y[pick];
            for (i, y) in self.y.iter().enumerate() {
                d2[i] = d2[i].min((y - *cj).powi(2));
            }
        }
        // Lloyd's k-means in 1-D on sorted data: each centre's cell is an interval of
        // the sorted values (ties to the lower index, as a nearest-centre scan that
        // keeps the first minimum), found by binary search; block sums come from the
        // prefix sums. O(k·log n) per round instead of O(n·k).
        let mut lo = [0usize; MAX_COMPONENTS];
        let mut hi = [0usize; MAX_COMPONENTS];
        hi[0] = n; // before the first round every event is in component 0
        for round in 0..100 {
            let mut order = [0usize; MAX_COMPONENTS];
            order.iter_mut().enumerate().for_each(|(i, o)| *o = i);
            order[..k].sort_by(|&a, &b| c[a].total_cmp(&c[b]).then(a.cmp(&b)));
            let (mut nlo, mut nhi) = ([0usize; MAX_COMPONENTS], [0usize; MAX_COMPONENTS]);
            let mut start = 0;
            let mut cur = order[0];
            for &j in &order[1..k] {
                if c[j] == c[cur] {
                    continue; // a duplicate centre: the lower index keeps every point
                }
                let (a, b) = (c[cur], c[j]);
                let to_b = |y: f64| {
                    (y - b).abs() < (y - a).abs() || ((y - b).abs() == (y - a).abs() && j < cur)
                };
                let end = start + self.y[start..].partition_point(|&y| !to_b(y));
                (nlo[cur], nhi[cur]) = (start, end);
                start = end;
                cur = j;
            }
            (nlo[cur], nhi[cur]) = (start, n);
            let changed = nlo != lo || nhi != hi;
            (lo, hi) = (nlo, nhi);
            for j in 0..k {
                if hi[j] > lo[j] {
                    c[j] = (self.prefix[hi[j]] - self.prefix[lo[j]]) / (hi[j] - lo[j]) as f64;
                }
            }
            if !changed && round > 0 {
                break;
            }
        }
        let mut label = vec![0usize; n];
        for j in 0..k {
            label[lo[j]..hi[j]].iter_mut().for_each(|l| *l = j);
        }
        self.params_from_partition(k, |i| label[i], &c)
    }
}

/// Whether two EM optima (y units) are the same up to the component order: weights,
/// means and sds within 1e-3 of each other after sorting by mean.
fn same_optimum(a: &Params, b: &Params, k: usize) -> bool {
    let sorted = |p: &Params| {
        let mut idx = [0usize; MAX_COMPONENTS];
        idx.iter_mut().enumerate().for_each(|(i, v)| *v = i);
        idx[..k].sort_by(|&i, &j| p.m[i].total_cmp(&p.m[j]));
        idx
    };
    let (ia, ib) = (sorted(a), sorted(b));
    (0..k).all(|j| {
        let (x, y) = (ia[j], ib[j]);
        (a.w[x] - b.w[y]).abs() < 1e-3
            && (a.m[x] - b.m[y]).abs() < 1e-3
            && (a.v[x].sqrt() - b.v[y].sqrt()).abs() < 1e-3
    })
}

/// The data as weighted groups of events, in y units: group g stands for `c[g]` events
/// with mean `y[g]`, within-group sum of squares `q[g]` = Σ(yᵢ − y[g])² and mean error
/// variance `e[g]`. The exact groups merge only identical (y, e) pairs (q = 0): EM on
/// them is EM on the events. The binned groups merge neighbours within a bin width;
/// their M-step uses the exact within-group moments (c, Σy, Σy²), only the
/// responsibilities are taken as constant within a group.
struct Groups {
    y: Vec<f64>,
    /// Empty for the plain mixture.
    e: Vec<f64>,
    c: Vec<f64>,
    q: Vec<f64>,
    /// Σ c (number of events).
    n: f64,
    /// Largest |mean| an extrapolated SQUAREM point may have ([`Standardised::mean_bound`]).
    bound: f64,
}

impl Groups {
    fn len(&self) -> usize {
        self.c.len()
    }

    fn exact(d: &Standardised) -> Groups {
        let e = d.e.as_deref();
        Groups::build(d, |s, j| d.y[j] == d.y[s] && e.is_none_or(|e| e[j] == e[s]))
    }

    /// Groups of consecutive sorted values spanning at most `h` (y units).
    fn binned(d: &Standardised, h: f64) -> Groups {
        Groups::build(d, |s, j| d.y[j] - d.y[s] <= h)
    }

    /// Groups of consecutive events (in the sorted order) that `same(first, j)` keeps
    /// together.
    fn build(d: &Standardised, same: impl Fn(usize, usize) -> bool) -> Groups {
        let n = d.y.len();
        let mut g = Groups {
            y: Vec::new(),
            e: Vec::new(),
            c: Vec::new(),
            q: Vec::new(),
            n: n as f64,
            bound: d.mean_bound(),
        };
        let mut s = 0;
        while s < n {
            let mut j = s + 1;
            while j < n && same(s, j) {
                j += 1;
            }
            let c = (j - s) as f64;
            // Shifted sums: accurate for a narrow group far from 0.
            let y0 = d.y[s];
            let ym = y0 + d.y[s..j].iter().map(|v| v - y0).sum::<f64>() / c;
            let q = if j - s > 1 {
                d.y[s..j].iter().map(|v| (v - ym).powi(2)).sum::<f64>()
            } else {
                0.0
            };
            g.y.push(if j - s > 1 { ym } else { y0 });
            g.c.push(c);
            g.q.push(q);
            if let Some(e) = &d.e {
                g.e.push(if j - s > 1 {
                    e[s..j].iter().sum::<f64>() / c
                } else {
                    e[s]
                });
            }
            s = j;
        }
        g
    }

    /// One EM pass: the mean log-likelihood per event of `p` (y units) and the
    /// M-step's parameters F(p).
    fn pass(&self, p: &Params, k: usize, floor: f64) -> (f64, Params) {
        if self.e.is_empty() {
            self.pass_impl::<false>(p, k, floor)
        } else {
            self.pass_impl::<true>(p, k, floor)
        }
    }

    /// E-step and M-step in one sweep. With errors (`XD`): Tᵢⱼ = σⱼ² + eᵢ,
    /// gᵢⱼ = σⱼ²/Tᵢⱼ, bᵢⱼ − μⱼ = gᵢⱼ·(yᵢ − μⱼ), Bᵢⱼ = σⱼ²·(1 − gᵢⱼ); without, gᵢⱼ = 1
    /// and Bᵢⱼ = 0 (and for eᵢ = 0 the `XD` arithmetic gives exactly these values:
    /// σ²/σ² = 1, σ²·0 = 0). The new mean is μⱼ + Σ r·d/N, the new variance
    /// Σ r·(d² + B)/N − (Σ r·d/N)² with d = bᵢⱼ − μⱼ (shifted sums, one sweep).
    fn pass_impl<const XD: bool>(&self, p: &Params, k: usize, floor: f64) -> (f64, Params) {
        let mut lw = [0.0; MAX_COMPONENTS];
        let mut half_ln_v = [0.0; MAX_COMPONENTS];
        let mut inv_v = [0.0; MAX_COMPONENTS];
        for j in 0..k {
            lw[j] = p.w[j].ln();
            half_ln_v[j] = 0.5 * p.v[j].ln();
            inv_v[j] = 1.0 / p.v[j];
        }
        let mut nk = [10.0 * f64::EPSILON; MAX_COMPONENTS];
        let mut s1 = [0.0; MAX_COMPONENTS];
        let mut s2 = [0.0; MAX_COMPONENTS];
        let mut t = [0.0; MAX_COMPONENTS];
        let mut dy = [0.0; MAX_COMPONENTS];
        let mut g = [1.0; MAX_COMPONENTS];
        let mut ll = 0.0;
        for i in 0..self.c.len() {
            let (y, c, q) = (self.y[i], self.c[i], self.q[i]);
            let mut mx = f64::NEG_INFINITY;
            for j in 0..k {
                let d = y - p.m[j];
                let (h, inv) = if XD {
                    let tv = p.v[j] + self.e[i];
                    g[j] = p.v[j] / tv;
                    (0.5 * tv.ln(), 1.0 / tv)
                } else {
                    (half_ln_v[j], inv_v[j])
                };
                // |y| ≤ √n and |μ| is bounded (see `mean_bound`), so d² is finite;
                // the cap only guards the product with 1/T.
                let v = lw[j] - h - 0.5 * (d * d * inv).min(f64::MAX);
                t[j] = v;
                dy[j] = d;
                mx = mx.max(v);
            }
            let mut s = 0.0;
            for v in t[..k].iter_mut() {
                *v = (*v - mx).exp();
                s += *v;
            }
            ll += c * (mx + s.ln());
            let inv_s = 1.0 / s;
            for j in 0..k {
                let r1 = t[j] * inv_s; // responsibility of one event of the group
                let r = r1 * c;
                let d = g[j] * dy[j];
                nk[j] += r;
                s1[j] += r * d;
                let b = if XD { p.v[j] * (1.0 - g[j]) } else { 0.0 };
                s2[j] += r * (d * d + b) + r1 * (g[j] * g[j] * q);
            }
        }
        let tn: f64 = nk[..k].iter().sum();
        let mut np = Params::default();
        for j in 0..k {
            let delta = s1[j] / nk[j];
            np.m[j] = p.m[j] + delta;
            // f64::max drops a NaN (0·∞ cannot occur, but the floor is the safe side).
            np.v[j] = (s2[j] / nk[j] - delta * delta).max(floor).min(1e200);
            np.w[j] = nk[j] / tn;
        }
        (ll / self.n - HALF_LN_2PI, np)
    }

    /// EM from `p` with SQUAREM acceleration (Varadhan & Roland 2008, scheme S3 with
    /// the adaptive step bound of their `SQUAREM` package) and a monotonicity
    /// safeguard; see the module docs. Stops when one plain EM step changes the mean
    /// log-likelihood by at most `tol`, or after `max_iter` passes.
    fn em(&self, p: Params, k: usize, floor: f64, opts: &FitOptions, finish: bool) -> Run {
        let mut met_tol = false;
        let mut met_at = 0usize;
        let mut passes = 0usize;
        let mut step_max = 1.0f64;
        let mut p0 = p;
        let (mut ll0, mut p1) = self.pass(&p0, k, floor);
        passes += 1;
        loop {
            if passes >= opts.max_iter {
                return Run {
                    p: p0,
                    ll: ll0,
                    n_iter: passes,
                    converged: met_tol,
                };
            }
            let (ll1, p2) = self.pass(&p1, k, floor);
            passes += 1;
            let gain = (ll1 - ll0).abs();
            if gain <= opts.tol && !met_tol {
                met_tol = true;
                met_at = passes;
            }
            if gain <= opts.tol
                && (!finish || passes >= 2 * met_at || step_norm(&p0, &p1, k) <= FINISH_STEP)
            {
                return Run {
                    p: p1,
                    ll: ll1,
                    n_iter: passes,
                    converged: true,
                };
            }
            if passes >= opts.max_iter {
                return Run {
                    p: p1,
                    ll: ll1,
                    n_iter: passes,
                    converged: met_tol,
                };
            }
            let (t0, t1, t2) = (theta(&p0, k), theta(&p1, k), theta(&p2, k));
            let (mut rr, mut vv) = (0.0, 0.0);
            for i in 0..3 * k {
                let r = t1[i] - t0[i];
                let v = t2[i] - t1[i] - r;
                rr += r * r;
                vv += v * v;
            }
            let alpha = if vv > 0.0 && (rr / vv).is_finite() {
                (rr / vv).sqrt().clamp(1.0, step_max)
            } else {
                1.0
            };
            let cand = if alpha == 1.0 {
                Some(p2)
            } else {
                let mut t = [0.0; 3 * MAX_COMPONENTS];
                for i in 0..3 * k {
                    let r = t1[i] - t0[i];
                    let v = t2[i] - t1[i] - r;
                    t[i] = t0[i] + 2.0 * alpha * r + alpha * alpha * v;
                }
                from_theta(&t, k, floor, self.bound)
            };
            if let Some(pc) = cand {
                let (llc, pc1) = self.pass(&pc, k, floor);
                passes += 1;
                // alpha = 1 is the plain EM step F(F(p0)): monotone by construction.
                // The slack keeps the decision away from llc ≈ ll1, where rounding of the
                // input (x → a·x + b) could flip it on a flat ridge.
                if alpha == 1.0 || (llc.is_finite() && llc >= ll1 - ACCEPT_SLACK) {
                    if alpha == step_max {
                        step_max = (4.0 * step_max).min(1e8);
                    }
                    (p0, ll0, p1) = (pc, llc, pc1);
                    continue;
                }
            }
            // The extrapolation lost likelihood: take the plain step p2 = F(p1) instead.
            step_max = (step_max / 4.0).max(1.0);
            if passes >= opts.max_iter {
                return Run {
                    p: p1,
                    ll: ll1,
                    n_iter: passes,
                    converged: met_tol,
                };
            }
            let (ll2, p3) = self.pass(&p2, k, floor);
            passes += 1;
            (p0, ll0, p1) = (p2, ll2, p3);
        }
    }
}

/// On the exact data (`finish`) EM goes on after meeting `tol` until a plain step also
/// moves no SQUAREM coordinate by more than `FINISH_STEP` (or the passes have doubled
/// since `tol` was met; `converged` still means "met `tol`"). Why: along a flat ridge a
/// stop at `tol` alone leaves the parameters wherever the accelerated iterates happened
/// to be, 1e-5 apart for rounding-level differences of the input (x → a·x + b); the
/// finishing cycles put them at the fixed point.
const FINISH_STEP: f64 = 1e-10;

/// An extrapolated SQUAREM point is kept when its mean log-likelihood is at least that
/// of F(p₀) minus this (nats per event).
const ACCEPT_SLACK: f64 = 1e-12;

/// Largest change of any SQUAREM coordinate (ln w, μ, ln σ² in y units) in one plain
/// EM step from p0 to p1 = F(p0).
fn step_norm(p0: &Params, p1: &Params, k: usize) -> f64 {
    let (a, b) = (theta(p0, k), theta(p1, k));
    a[..3 * k]
        .iter()
        .zip(&b[..3 * k])
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// SQUAREM coordinates: (ln wⱼ, μⱼ, ln σⱼ²), unconstrained.
fn theta(p: &Params, k: usize) -> [f64; 3 * MAX_COMPONENTS] {
    let mut t = [0.0; 3 * MAX_COMPONENTS];
    for j in 0..k {
        t[j] = p.w[j].ln();
        t[k + j] = p.m[j];
        t[2 * k + j] = p.v[j].ln();
    }
    t
}

/// Parameters from SQUAREM coordinates (weights renormalised, variances floored);
/// `None` when they are not usable (non-finite, a weight underflowing to 0, a mean
/// beyond `bound`).
fn from_theta(t: &[f64; 3 * MAX_COMPONENTS], k: usize, floor: f64, bound: f64) -> Option<Params> {
    let mut p = Params::default();
    let top = t[..k].iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if !top.is_finite() {
        return None;
    }
    let mut tw = 0.0;
    for (w, tj) in p.w[..k].iter_mut().zip(&t[..k]) {
        *w = (tj - top).exp();
        tw += *w;
    }
    for j in 0..k {
        p.w[j] /= tw;
        p.m[j] = t[k + j];
        p.v[j] = t[2 * k + j].exp().max(floor);
        if !(p.w[j] > 1e-300 && p.m[j].abs() <= bound && p.v[j] <= 1e200) {
            return None;
        }
    }
    Some(p)
}

/// The outcome of one EM run (y units).
#[derive(Debug, Clone, Copy)]
struct Run {
    p: Params,
    /// Mean log-likelihood per event of `p`.
    ll: f64,
    /// EM passes (one E-step and its M-step each).
    n_iter: usize,
    converged: bool,
}

/// EM parameters in y units (weights, means, variances).
#[derive(Debug, Clone, Copy, Default)]
struct Params {
    w: [f64; MAX_COMPONENTS],
    m: [f64; MAX_COMPONENTS],
    v: [f64; MAX_COMPONENTS],
}

/// The plain EM of the original implementation (no binning, no acceleration): the
/// reference the fast path is tested against.
#[cfg(test)]
impl Standardised {
    /// EM from `p`; returns the final parameters, their mean log-likelihood (y units),
    /// the number of M-steps and whether `tol` was met.
    fn em_reference(
        &self,
        mut p: Params,
        opts: &FitOptions,
        resp: &mut [f64],
    ) -> (Params, f64, usize, bool) {
        let k = resp.len() / self.y.len();
        let n = self.y.len() as f64;
        let mut prev: Option<f64> = None;
        let mut n_iter = 0;
        let mut c = [0.0; MAX_COMPONENTS];
        let mut inv_sd = [0.0; MAX_COMPONENTS];
        loop {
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

/// The original `fit` (plain EM from every initialisation, best log-likelihood kept),
/// `Components::Fixed` only: the reference optimum of the tests.
#[cfg(test)]
pub(crate) fn fit_reference(x: &[f64], opts: &FitOptions) -> FitResult {
    let Components::Fixed(k_req) = opts.components else {
        panic!("fit_reference: Fixed(k) only")
    };
    let data = Standardised::checked(x, None, opts).expect("valid input");
    let k = k_req.min(data.n_distinct);
    let mut rng = Rng::new(opts.seed);
    let mut resp = vec![0.0; data.y.len() * k];
    let mut best: Option<Run> = None;
    for trial in 0..opts.n_init {
        let init = if trial == 0 {
            data.init_quantile(k)
        } else {
            data.init_kmeanspp(k, &mut rng)
        };
        let (p, ll, n_iter, converged) = data.em_reference(init, opts, &mut resp);
        if best.as_ref().is_none_or(|b| ll > b.ll) {
            best = Some(Run {
                p,
                ll,
                n_iter,
                converged,
            });
        }
    }
    data.result(&best.expect("n_init ≥ 1"), k, k_req, false)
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
        let p = format!("{}/../tests/fixtures/{name}", env!("CARGO_MANIFEST_DIR"));
        serde_json::from_str(&std::fs::read_to_string(&p).expect("fixture")).expect("fixture json")
    }

    /// Tolerances: weights and sds within 1 % relative; means (of ln K, which may be
    /// near 0) within 0.01·max(1, |mean|) absolute; log-likelihood at least sklearn's
    /// − 1e-6 (both maximise the same likelihood; ours may be higher).
    fn check_against_sklearn(name: &str, opts: FitOptions) -> FitResult {
        let f = load(name);
        let r = fit(
            &f.x,
            &FitOptions {
                components: Components::Fixed(f.k),
                ..opts
            },
        )
        .unwrap();
        let g = &r.model;
        eprintln!(
            "{name}: ours w {:?} m {:?} s {:?} ll {} (iter {}, conv {}); sklearn w {:?} m {:?} s {:?} ll {}",
            g.weights(), g.means(), g.sds(), r.log_likelihood, r.n_iter, r.converged, f.weights, f.means, f.sds, f.mean_log_likelihood
        );
        assert_eq!(g.n_components(), f.k);
        for j in 0..f.k {
            assert!(
                (g.weights()[j] / f.weights[j] - 1.0).abs() < 0.01,
                "{name} weight {j}"
            );
            assert!((g.sds()[j] / f.sds[j] - 1.0).abs() < 0.01, "{name} sd {j}");
            assert!(
                (g.means()[j] - f.means[j]).abs() < 0.01 * f.means[j].abs().max(1.0),
                "{name} mean {j}"
            );
        }
        assert!(
            r.log_likelihood >= f.mean_log_likelihood - 1e-6,
            "{name}: ll {} < sklearn {}",
            r.log_likelihood,
            f.mean_log_likelihood
        );
        // BIC is the same formula as sklearn's: it follows from the likelihoods.
        assert!(
            (r.bic - f.bic).abs() <= 2.0 * f.x.len() as f64 * 1e-6 + 1e-6 * f.bic.abs()
                || r.bic < f.bic,
            "{name} bic {} vs {}",
            r.bic,
            f.bic
        );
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
        // The 3-component likelihood is flat along a ridge: sklearn needs 6049
        // iterations at tol 1e-10, plain EM about 5950. SQUAREM converges within the
        // default max_iter of 2000 passes, with the default 10 initialisations.
        let r = check_against_sklearn("gmm_3.json", FitOptions::default());
        assert!(r.converged && r.n_iter < 2000, "{} passes", r.n_iter);
        // And at the reference's optimum (plain EM to convergence, 3 starts).
        let f = load("gmm_3.json");
        let reference = fit_reference(
            &f.x,
            &FitOptions {
                components: Components::Fixed(3),
                max_iter: 20_000,
                n_init: 3,
                ..FitOptions::default()
            },
        );
        assert!(reference.converged);
        assert!(
            (r.log_likelihood - reference.log_likelihood).abs() < 1e-6,
            "{} vs {}",
            r.log_likelihood,
            reference.log_likelihood
        );
    }

    #[test]
    fn auto_picks_by_bic() {
        let f = load("gmm_2.json");
        // Two initialisations and 300 iterations keep the debug-build test short; the
        // assertions are about the selection, not the optimum.
        let r = fit(
            &f.x,
            &FitOptions {
                components: Components::Auto { max: 4 },
                n_init: 2,
                max_iter: 300,
                ..FitOptions::default()
            },
        )
        .unwrap();
        assert_eq!(r.bic_by_k.len(), 4);
        let min = r.bic_by_k.iter().map(|b| b.1).fold(f64::INFINITY, f64::min);
        assert_eq!(r.bic, min);
        // Each candidate's BIC is its own model's BIC on the data.
        assert!((r.model.bic(&f.x) - r.bic).abs() < 1e-6 * r.bic.abs());
        // Single Gaussian closed form: ML mean and (population) sd.
        let n = f.x.len() as f64;
        let m = f.x.iter().sum::<f64>() / n;
        let s = (f.x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / n).sqrt();
        let r1 = fit(
            &f.x,
            &FitOptions {
                components: Components::Fixed(1),
                ..FitOptions::default()
            },
        )
        .unwrap();
        assert!(
            (r1.model.means()[0] - m).abs() < 1e-12 && (r1.model.sds()[0] / s - 1.0).abs() < 1e-12
        );
        let ll1 = -0.5 * (2.0 * std::f64::consts::PI * s * s).ln() - 0.5;
        assert!((r1.log_likelihood - ll1).abs() < 1e-12);
        assert!((r.bic_by_k[0].1 - (-2.0 * n * ll1 + 2.0 * n.ln())).abs() < 1e-6);
    }

    #[test]
    fn errors() {
        let o = FitOptions::default();
        assert_eq!(fit(&[], &o), Err(MixtureError::Empty));
        assert_eq!(
            fit(&[1.0, 2.0, f64::NAN, 3.0], &o).unwrap_err().to_string(),
            "value at index 2 is not finite (NaN)"
        );
        assert!(matches!(
            fit(&[1.0, f64::INFINITY], &o),
            Err(MixtureError::NonFinite { index: 1, .. })
        ));
        assert_eq!(
            fit(
                &[1.0],
                &FitOptions {
                    components: Components::Fixed(0),
                    ..o
                }
            ),
            Err(MixtureError::NoComponents(0))
        );
        assert_eq!(
            fit(
                &[1.0],
                &FitOptions {
                    components: Components::Auto { max: 0 },
                    ..o
                }
            ),
            Err(MixtureError::NoComponents(0))
        );
        assert_eq!(
            fit(
                &[1.0],
                &FitOptions {
                    components: Components::Fixed(9),
                    ..o
                }
            ),
            Err(MixtureError::TooManyComponents(9))
        );
        assert!(matches!(
            fit(
                &[1.0],
                &FitOptions {
                    var_floor: 0.0,
                    ..o
                }
            ),
            Err(MixtureError::InvalidOption {
                name: "var_floor",
                ..
            })
        ));
        assert!(matches!(
            fit(&[1.0], &FitOptions { tol: f64::NAN, ..o }),
            Err(MixtureError::InvalidOption { name: "tol", .. })
        ));
        assert!(matches!(
            fit(&[1.0], &FitOptions { n_init: 0, ..o }),
            Err(MixtureError::InvalidOption { name: "n_init", .. })
        ));
        assert!(matches!(
            fit(&[1.0], &FitOptions { max_iter: 0, ..o }),
            Err(MixtureError::InvalidOption {
                name: "max_iter",
                ..
            })
        ));
    }

    fn finite(r: &FitResult) -> bool {
        let g = &r.model;
        r.log_likelihood.is_finite()
            && r.bic.is_finite()
            && g.weights()
                .iter()
                .chain(g.means())
                .chain(g.sds())
                .all(|v| v.is_finite())
            && g.sds().iter().all(|s| *s > 0.0)
    }

    #[test]
    fn degenerate_inputs() {
        let o = FitOptions {
            components: Components::Fixed(3),
            ..FitOptions::default()
        };
        // All identical: one component at the value, sd at the floor.
        let r = fit(&[0.5; 100], &o).unwrap();
        assert!(finite(&r));
        assert_eq!(r.model.n_components(), 1);
        assert_eq!(r.requested_components, 3);
        assert_eq!(r.model.means()[0], 0.5);
        assert!(
            (r.model.sds()[0] - 1e-3).abs() < 1e-15,
            "sd = sqrt(var_floor)"
        );
        // Single event.
        let r = fit(&[-1.7], &o).unwrap();
        assert!(finite(&r) && r.model.n_components() == 1 && r.model.means()[0] == -1.7);
        // More components than distinct values: reduced to 2, at the two values.
        let x: Vec<f64> = (0..50)
            .map(|i| if i % 3 == 0 { 1.0 } else { 2.0 })
            .collect();
        let r = fit(
            &x,
            &FitOptions {
                components: Components::Fixed(5),
                ..FitOptions::default()
            },
        )
        .unwrap();
        assert!(finite(&r));
        assert_eq!(r.model.n_components(), 2);
        assert!((r.model.means()[0] - 1.0).abs() < 1e-9 && (r.model.means()[1] - 2.0).abs() < 1e-9);
        assert!((r.model.weights()[0] - 17.0 / 50.0).abs() < 1e-9);
        // Auto never asks for more than the distinct values.
        let r = fit(
            &[3.0, 3.0, 4.0],
            &FitOptions {
                components: Components::Auto { max: 4 },
                ..FitOptions::default()
            },
        )
        .unwrap();
        assert!(finite(&r) && r.bic_by_k.len() == 2);
    }

    /// x = 1e6 + 1e-4·z: without centring, x² sums lose every digit of the spread.
    #[test]
    fn huge_offset_tiny_spread() {
        let mut rng = Rng::new(5);
        let z: Vec<f64> = (0..1000)
            .map(|i| {
                if i % 2 == 0 {
                    rng.normal() - 4.0
                } else {
                    rng.normal() + 4.0
                }
            })
            .collect();
        let x: Vec<f64> = z.iter().map(|v| 1e6 + 1e-4 * v).collect();
        let o = FitOptions {
            var_floor: 1e-20,
            ..FitOptions::default()
        };
        let rz = fit(&z, &o).unwrap();
        let rx = fit(&x, &o).unwrap();
        assert!(finite(&rx));
        for j in 0..2 {
            assert!(
                ((rx.model.means()[j] - 1e6) / 1e-4 - rz.model.means()[j]).abs() < 1e-4,
                "mean {j}"
            );
            assert!(
                (rx.model.sds()[j] / 1e-4 / rz.model.sds()[j] - 1.0).abs() < 1e-6,
                "sd {j}"
            );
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
        (0..n)
            .map(|_| {
                if r.uniform() < 0.3 {
                    -2.5 + 0.5 * r.normal()
                } else {
                    -1.5 + 0.45 * r.normal()
                }
            })
            .collect()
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

        /// x → 2^k·x: the fit's arithmetic is equivariant, so the fit is the same to the
        /// last bit (a power of two scales every intermediate exactly, and the floor is
        /// scaled with it). Only the log-likelihood, a sum of logs, shifts by −k·ln 2 with
        /// its own rounding.
        #[test]
        fn power_of_two_scaling_is_exact(seed in 0u64..1000, n in 20usize..300, k in -12i32..=12) {
            let a = 2f64.powi(k);
            let x = sample(seed, n);
            let y: Vec<f64> = x.iter().map(|v| a * v).collect();
            let o = FitOptions { n_init: 3, var_floor: 1e-12, ..FitOptions::default() };
            let fx = fit(&x, &o).unwrap();
            let fy = fit(&y, &FitOptions { var_floor: 1e-12 * a * a, ..o }).unwrap();
            prop_assert_eq!(fx.model.n_components(), fy.model.n_components());
            for j in 0..fx.model.n_components() {
                prop_assert_eq!(fy.model.means()[j] / a, fx.model.means()[j]);
                prop_assert_eq!(fy.model.sds()[j] / a, fx.model.sds()[j]);
                prop_assert_eq!(fy.model.weights()[j], fx.model.weights()[j]);
            }
            prop_assert!((fy.log_likelihood - (fx.log_likelihood - a.ln())).abs() < 1e-12);
        }

        /// x → a·x + b, any a and b: the same optimum. Rounding differs from the scaled
        /// fit's, so EM, whose stopping rule is a gain in log-likelihood, stops at another
        /// point of a flat ridge (these samples are two close, overlapping Gaussians, the
        /// flattest case): seed 681, n 167, a 0.01 stops a mean 0.005 (0.7 % of its sd)
        /// and a weight 0.001 apart, with log-likelihoods 5e-8 per event apart. So the
        /// likelihood is held to 1e-6 per event (another optimum is ≥ 1e-3 away), and the
        /// parameters to what tells another decomposition or a label swap from a ridge:
        /// 5 % of the sd for means and sds, 0.02 for weights.
        #[test]
        fn affine_equivariance(seed in 0u64..1000, n in 20usize..300, a in 0.01f64..100.0, b in -1e3f64..1e3) {
            let x = sample(seed, n);
            let y: Vec<f64> = x.iter().map(|v| a * v + b).collect();
            // Floor scaled too, so that it binds (or not) alike.
            let o = FitOptions { n_init: 3, var_floor: 1e-12, ..FitOptions::default() };
            let fx = fit(&x, &o).unwrap();
            let fy = fit(&y, &FitOptions { var_floor: 1e-12 * a * a, ..o }).unwrap();
            prop_assert_eq!(fx.model.n_components(), fy.model.n_components());
            // A component at the 1e-6 sd floor is a collapse onto a point, a likelihood
            // spike this floor allows at small n; whether EM falls into it depends on
            // rounding (seed 397, n 47, a 75.9, b 167: the scaled fit collapsed, sd 1e-6
            // in x units, ll −0.68 against −0.89). Equivariance is a property of the
            // optima that are not spikes.
            let spike = |m: &Gmm, scale: f64| m.sds().iter().any(|&sd| sd < 1e-4 * scale);
            prop_assume!(!spike(&fx.model, 1.0) && !spike(&fy.model, a));
            prop_assert!((fy.log_likelihood - (fx.log_likelihood - a.ln())).abs() < 1e-6);
            for j in 0..fx.model.n_components() {
                let sd = fx.model.sds()[j];
                // b/a: b itself carries rounding of |b|·ε, which is |b|/a·ε in x units.
                let tol = 0.05 * sd + 1e-12 * (b.abs() / a);
                prop_assert!(((fy.model.means()[j] - b) / a - fx.model.means()[j]).abs() < tol);
                prop_assert!((fy.model.sds()[j] / a / sd - 1.0).abs() < 0.05);
                prop_assert!((fy.model.weights()[j] - fx.model.weights()[j]).abs() < 0.02);
            }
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

#[cfg(test)]
mod fast_tests {
    use super::*;
    use crate::rng::Rng;
    use proptest::prelude::*;

    /// The flat 3-component ridge of the brief: 0.04·N(−2.9, 0.55) + 0.48·N(−1.5, 0.3)
    /// + 0.48·N(1.0, 0.6).
    fn ridge(n: usize, seed: u64) -> Vec<f64> {
        let mut r = Rng::new(seed);
        (0..n)
            .map(|_| {
                let u = r.uniform();
                if u < 0.04 {
                    -2.9 + 0.55 * r.normal()
                } else if u < 0.52 {
                    -1.5 + 0.3 * r.normal()
                } else {
                    1.0 + 0.6 * r.normal()
                }
            })
            .collect()
    }

    /// Forces the binned multi-start phase on small data.
    const BINNED: Tuning = Tuning {
        bin_width: 1.0 / 64.0,
        min_compression: 1.0,
        n_polish: 2,
        polish_margin: 1e-3,
        binned_tol: 1e-8,
    };

    fn three(n_init: usize) -> FitOptions {
        FitOptions {
            components: Components::Fixed(3),
            n_init,
            max_iter: 100_000,
            ..FitOptions::default()
        }
    }

    /// Same optimum as the plain-EM reference (converged, max_iter 100 000) on the
    /// ridge, with exact multi-start (the default at this n) and with the binned phase.
    #[test]
    fn ridge_same_optimum_as_reference() {
        let x = ridge(3000, 2);
        let o = three(3);
        let r = fit_reference(&x, &o);
        assert!(r.converged);
        for (name, t) in [("exact", Tuning::DEFAULT), ("binned", BINNED)] {
            let f = fit_with(&x, None, &o, &t).unwrap();
            eprintln!(
                "{name}: ll {} (n_iter {}) vs reference {} (n_iter {}); {:?} vs {:?}",
                f.log_likelihood, f.n_iter, r.log_likelihood, r.n_iter, f.model, r.model
            );
            assert!(f.converged);
            assert!((f.log_likelihood - r.log_likelihood).abs() < 1e-6, "{name}");
            assert!(
                f.log_likelihood >= r.log_likelihood - 1e-9,
                "{name}: the accelerated EM stops nearer the optimum"
            );
            assert!((f.model.mean_log_likelihood(&x).unwrap() - f.log_likelihood).abs() < 1e-10);
            for j in 0..3 {
                assert!(
                    (f.model.means()[j] - r.model.means()[j]).abs() < 0.05,
                    "{name} mean {j}"
                );
            }
        }
    }

    /// The production setting on 20 000 values, 10 starts (binned phase on): release
    /// only (`cargo test --release --no-default-features --lib ridge_20k -- --ignored`).
    #[test]
    #[ignore = "slow in a debug build: the reference EM needs minutes"]
    fn ridge_20k_same_optimum_as_reference() {
        for seed in [1, 2, 3] {
            let x = ridge(20_000, seed);
            let o = FitOptions {
                components: Components::Fixed(3),
                ..FitOptions::default()
            };
            let r = fit_reference(
                &x,
                &FitOptions {
                    max_iter: 100_000,
                    ..o
                },
            );
            let f = fit(&x, &o).unwrap();
            eprintln!(
                "seed {seed}: ll {} (n_iter {}, conv {}) vs reference {} (n_iter {}); {:?} vs {:?}",
                f.log_likelihood,
                f.n_iter,
                f.converged,
                r.log_likelihood,
                r.n_iter,
                f.model,
                r.model
            );
            assert!(f.converged && r.converged);
            assert!((f.log_likelihood - r.log_likelihood).abs() < 1e-6);
        }
    }

    /// One deconvolved EM pass against the formulas of Bovy et al. written out per event
    /// (qᵢⱼ, bᵢⱼ, Bᵢⱼ), with the same N = Σq + 10ε regulariser.
    #[test]
    fn xd_pass_matches_textbook_formulas() {
        let mut rng = Rng::new(3);
        let x: Vec<f64> = (0..500)
            .map(|i| {
                if i % 3 == 0 {
                    rng.normal() - 2.0
                } else {
                    0.5 * rng.normal() + 1.0
                }
            })
            .collect();
        let e: Vec<f64> = (0..500)
            .map(|i| if i % 7 == 0 { 0.0 } else { rng.range(0.0, 0.8) })
            .collect();
        let d = Standardised::new(&x, Some(&e), 1e-6);
        let g = Groups::exact(&d);
        let k = 2;
        let p = Params {
            w: [0.3, 0.7, 0., 0., 0., 0., 0., 0.],
            m: [-1.0, 0.6, 0., 0., 0., 0., 0., 0.],
            v: [0.5, 0.2, 0., 0., 0., 0., 0., 0.],
        };
        let (ll, np) = g.pass(&p, k, d.floor);
        let ye = d.y.iter().zip(d.e.as_ref().unwrap());
        let (mut sq, mut sqb, mut llr) = ([10.0 * f64::EPSILON; 2], [0.0; 2], 0.0);
        let mut qs = Vec::new();
        for (&y, &ei) in ye.clone() {
            let dens: Vec<f64> = (0..k)
                .map(|j| {
                    p.w[j] * (-(y - p.m[j]).powi(2) / (2.0 * (p.v[j] + ei))).exp()
                        / (2.0 * std::f64::consts::PI * (p.v[j] + ei)).sqrt()
                })
                .collect();
            let tot: f64 = dens.iter().sum();
            llr += tot.ln();
            let q: Vec<f64> = dens.iter().map(|v| v / tot).collect();
            for j in 0..k {
                let t = p.v[j] + ei;
                let b = p.m[j] + p.v[j] * (y - p.m[j]) / t;
                sq[j] += q[j];
                sqb[j] += q[j] * b;
            }
            qs.push(q);
        }
        let mu: Vec<f64> = (0..k).map(|j| sqb[j] / sq[j]).collect();
        let mut sv = [0.0; 2];
        for ((&y, &ei), q) in ye.zip(&qs) {
            for j in 0..k {
                let t = p.v[j] + ei;
                let b = p.m[j] + p.v[j] * (y - p.m[j]) / t;
                let bb = p.v[j] - p.v[j] * p.v[j] / t;
                sv[j] += q[j] * ((mu[j] - b).powi(2) + bb);
            }
        }
        assert!((ll - llr / 500.0).abs() < 1e-12, "{ll} vs {}", llr / 500.0);
        for j in 0..k {
            assert!((np.w[j] - sq[j] / (sq[0] + sq[1])).abs() < 1e-12);
            assert!((np.m[j] - mu[j]).abs() < 1e-12);
            assert!(
                (np.v[j] - sv[j] / sq[j]).abs() < 1e-12,
                "{} vs {}",
                np.v[j],
                sv[j] / sq[j]
            );
        }
    }

    /// Known truth: 0.4·N(−1, 0.3²) + 0.6·N(1.5, 0.5²) measured with heteroscedastic errors
    /// eᵢ ~ U[0, 4·0.3²]. The deconvolved fit recovers w, μ, σ within 4 standard errors
    /// (SE of μⱼ: √(mean(σⱼ² + e)/nⱼ); of σⱼ: √(mean((σⱼ² + e)²)/(2nⱼ))/σⱼ, the
    /// heteroscedastic Fisher information of σⱼ² without the mixing, inflated by 1.5 for
    /// it); the plain fit's σ is inflated by more than 10 of those standard errors.
    #[test]
    fn xd_recovers_known_truth() {
        let n = 20_000;
        let (w, mu, sd) = ([0.4, 0.6], [-1.0, 1.5], [0.3, 0.5]);
        let mut rng = Rng::new(11);
        let mut x = Vec::with_capacity(n);
        let mut e = Vec::with_capacity(n);
        for _ in 0..n {
            let j = usize::from(rng.uniform() >= w[0]);
            let ei = rng.range(0.0, 4.0 * 0.09);
            x.push(mu[j] + sd[j] * rng.normal() + ei.sqrt() * rng.normal());
            e.push(ei);
        }
        let o = FitOptions {
            n_init: 3,
            ..FitOptions::default()
        };
        let r = fit_xd(&x, &e, &o).unwrap();
        let plain = fit(&x, &o).unwrap();
        eprintln!(
            "xd {:?} ll {} n_iter {}; plain {:?}",
            r.model, r.log_likelihood, r.n_iter, plain.model
        );
        assert!(r.converged);
        let (me, me2) = (0.18, 0.09 * 0.09 * 4.0 * 4.0 / 3.0); // E e, E e² for U[0, 0.36]
        for j in 0..2 {
            let nj = n as f64 * w[j];
            let v = sd[j] * sd[j];
            let se_mu = ((v + me) / nj).sqrt();
            let se_sd = 1.5 * ((v * v + 2.0 * v * me + me2) / (2.0 * nj)).sqrt() / sd[j];
            let se_w = (w[j] * (1.0 - w[j]) / n as f64).sqrt() * 1.5;
            let g = &r.model;
            assert!(
                (g.means()[j] - mu[j]).abs() < 4.0 * se_mu,
                "mean {j}: {} ± {se_mu}",
                g.means()[j]
            );
            assert!(
                (g.sds()[j] - sd[j]).abs() < 4.0 * se_sd,
                "sd {j}: {} ± {se_sd}",
                g.sds()[j]
            );
            assert!(
                (g.weights()[j] - w[j]).abs() < 4.0 * se_w,
                "weight {j}: {} ± {se_w}",
                g.weights()[j]
            );
            assert!(
                plain.model.sds()[j] > sd[j] + 10.0 * se_sd,
                "plain sd {j} = {} not inflated",
                plain.model.sds()[j]
            );
        }
        // The reported likelihood is the deconvolved model's own.
        assert!((r.model.mean_log_likelihood_xd(&x, &e).unwrap() - r.log_likelihood).abs() < 1e-10);
        assert!(
            (r.bic - (-2.0 * n as f64 * r.log_likelihood + 5.0 * (n as f64).ln())).abs() < 1e-6
        );
    }

    /// One component: the ML estimate of the heteroscedastic normal model
    /// xᵢ ~ N(μ, σ² + eᵢ), found independently: μ(s) = Σ(xᵢ/Tᵢ)/Σ(1/Tᵢ) with Tᵢ = s + eᵢ,
    /// and s = σ² the root of the profile score Σ[(xᵢ − μ(s))²/Tᵢ² − 1/Tᵢ], by bisection.
    #[test]
    fn xd_single_component_closed_form() {
        let mut rng = Rng::new(7);
        let n = 2000;
        let e: Vec<f64> = (0..n).map(|_| rng.range(0.0, 2.0)).collect();
        let x: Vec<f64> = e
            .iter()
            .map(|ei| 3.0 + 0.8 * rng.normal() + ei.sqrt() * rng.normal())
            .collect();
        let mu_of = |s: f64| {
            let (a, b) = x.iter().zip(&e).fold((0.0, 0.0), |(a, b), (xi, ei)| {
                (a + xi / (s + ei), b + 1.0 / (s + ei))
            });
            a / b
        };
        let score = |s: f64| {
            let m = mu_of(s);
            x.iter()
                .zip(&e)
                .map(|(xi, ei)| (xi - m).powi(2) / (s + ei).powi(2) - 1.0 / (s + ei))
                .sum::<f64>()
        };
        let (mut lo, mut hi) = (1e-6, 20.0);
        assert!(score(lo) > 0.0 && score(hi) < 0.0);
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if score(mid) > 0.0 {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let s = 0.5 * (lo + hi);
        let r = fit_xd(
            &x,
            &e,
            &FitOptions {
                components: Components::Fixed(1),
                tol: 1e-14,
                ..FitOptions::default()
            },
        )
        .unwrap();
        eprintln!(
            "closed form mu {} sd {}; fit {:?} (n_iter {})",
            mu_of(s),
            s.sqrt(),
            r.model,
            r.n_iter
        );
        assert!((r.model.means()[0] - mu_of(s)).abs() < 1e-6);
        assert!((r.model.sds()[0] / s.sqrt() - 1.0).abs() < 1e-6);
        assert!((r.model.weights()[0] - 1.0).abs() < 1e-15);
    }

    #[test]
    fn xd_errors() {
        let o = FitOptions::default();
        assert_eq!(
            fit_xd(&[1.0, 2.0], &[0.1], &o),
            Err(MixtureError::LengthMismatch { x: 2, err_var: 1 })
        );
        assert_eq!(fit_xd(&[], &[], &o), Err(MixtureError::Empty));
        assert!(matches!(
            fit_xd(&[1.0, f64::NAN], &[0.0, 0.0], &o),
            Err(MixtureError::NonFinite { index: 1, .. })
        ));
        assert!(matches!(
            fit_xd(&[1.0, 2.0, 3.0], &[0.0, 0.0, -1e-3], &o),
            Err(MixtureError::InvalidErrorVariance { index: 2, .. })
        ));
        assert!(matches!(
            fit_xd(&[1.0, 2.0], &[f64::NAN, 0.0], &o),
            Err(MixtureError::InvalidErrorVariance { index: 0, .. })
        ));
        assert!(matches!(
            fit_xd(&[1.0, 2.0], &[0.0, f64::INFINITY], &o),
            Err(MixtureError::InvalidErrorVariance { index: 1, .. })
        ));
        assert_eq!(
            fit_xd(&[1.0, 2.0], &[0.0, -0.5], &o)
                .unwrap_err()
                .to_string(),
            "error variance at index 1 is not finite and >= 0 (-0.5)"
        );
        let g = Gmm::new(vec![1.0], vec![0.0], vec![1.0]).unwrap();
        assert!(matches!(
            refine(&[1.0], Some(&[]), &g, &o),
            Err(MixtureError::LengthMismatch { .. })
        ));
        assert_eq!(refine(&[], None, &g, &o), Err(MixtureError::Empty));
    }

    /// refine from a fit's own optimum stays there; from a permuted start it keeps the
    /// start's order; from a perturbed start it climbs to a local optimum.
    #[test]
    fn refine_keeps_order_and_climbs() {
        let x = ridge(2000, 5);
        let mut rng = Rng::new(1);
        let e: Vec<f64> = (0..x.len()).map(|_| rng.range(0.0, 0.05)).collect();
        let o = FitOptions {
            components: Components::Fixed(3),
            n_init: 3,
            max_iter: 100_000,
            ..FitOptions::default()
        };
        for err in [None, Some(&e[..])] {
            let f = match err {
                None => fit(&x, &o).unwrap(),
                Some(e) => fit_xd(&x, e, &o).unwrap(),
            };
            let g = &f.model;
            let rev = |v: &[f64]| v.iter().rev().copied().collect::<Vec<f64>>();
            let start = Gmm::new_labelled(rev(g.weights()), rev(g.means()), rev(g.sds())).unwrap();
            let r = refine(&x, err, &start, &o).unwrap();
            assert!(r.converged);
            assert!(
                (r.log_likelihood - f.log_likelihood).abs() < 1e-9,
                "{} vs {}",
                r.log_likelihood,
                f.log_likelihood
            );
            for j in 0..3 {
                assert!(
                    (r.model.means()[j] - g.means()[2 - j]).abs() < 1e-3,
                    "order kept, mean {j}"
                );
            }
            // A perturbed start: means shifted, sds widened, equal weights.
            let start = Gmm::new_labelled(
                vec![1.0; 3],
                g.means().iter().map(|m| m + 0.3).collect(),
                g.sds().iter().map(|s| 1.5 * s).collect(),
            )
            .unwrap();
            let ll0 = match err {
                None => start.mean_log_likelihood(&x).unwrap(),
                Some(e) => start.mean_log_likelihood_xd(&x, e).unwrap(),
            };
            let r = refine(&x, err, &start, &o).unwrap();
            assert!(r.log_likelihood > ll0 + 1e-3 && r.log_likelihood <= f.log_likelihood + 1e-9);
            assert_eq!(r.bic_by_k, vec![(3, r.bic)]);
            let own = match err {
                None => r.model.mean_log_likelihood(&x).unwrap(),
                Some(e) => r.model.mean_log_likelihood_xd(&x, e).unwrap(),
            };
            assert!((own - r.log_likelihood).abs() < 1e-10);
        }
    }

    fn sample(seed: u64, n: usize) -> Vec<f64> {
        let mut r = Rng::new(seed);
        (0..n)
            .map(|_| {
                if r.uniform() < 0.3 {
                    -2.5 + 0.5 * r.normal()
                } else {
                    -1.5 + 0.45 * r.normal()
                }
            })
            .collect()
    }

    fn close(a: &FitResult, b: &FitResult) -> bool {
        let (g, h) = (&a.model, &b.model);
        g.n_components() == h.n_components()
            && (a.log_likelihood - b.log_likelihood).abs() < 1e-9
            && g.weights()
                .iter()
                .zip(h.weights())
                .chain(g.means().iter().zip(h.means()))
                .chain(g.sds().iter().zip(h.sds()))
                .all(|(u, v)| (u - v).abs() < 1e-9)
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(16))]

        /// Zero errors: the deconvolved fit is the plain fit (to 1e-9), exact and binned.
        #[test]
        fn xd_with_zero_errors_is_plain(seed in 0u64..1000, n in 5usize..400, k in 1usize..4, binned in any::<bool>()) {
            let x = sample(seed, n);
            let o = FitOptions { components: Components::Fixed(k), n_init: 2, ..FitOptions::default() };
            let t = if binned { BINNED } else { Tuning::DEFAULT };
            let a = fit_with(&x, None, &o, &t).unwrap();
            let b = fit_with(&x, Some(&vec![0.0; n]), &o, &t).unwrap();
            prop_assert!(close(&a, &b), "{:?} vs {:?}", a, b);
            prop_assert_eq!(a.n_iter, b.n_iter);
        }

        /// Deconvolved fit: shuffling the (x, e) pairs changes nothing (bit for bit), and
        /// x → a·x + b with e → a²·e maps the fit (means, sds, ll shift −ln a).
        #[test]
        fn xd_order_invariance_and_affine(seed in 0u64..1000, n in 50usize..300, a in 0.01f64..100.0, b in -1e3f64..1e3) {
            let x = sample(seed, n);
            let mut r = Rng::new(seed ^ 0x55);
            let e: Vec<f64> = (0..n).map(|_| r.range(0.0, 0.3)).collect();
            let o = FitOptions { n_init: 3, var_floor: 1e-12, ..FitOptions::default() };
            let f = fit_xd(&x, &e, &o).unwrap();
            let mut idx: Vec<usize> = (0..n).collect();
            for i in (1..n).rev() {
                idx.swap(i, r.below(i as u64 + 1) as usize);
            }
            let (xs, es): (Vec<f64>, Vec<f64>) = idx.iter().map(|&i| (x[i], e[i])).unzip();
            let g = fit_xd(&xs, &es, &o).unwrap();
            prop_assert_eq!(&f.model, &g.model);
            prop_assert_eq!(f.log_likelihood, g.log_likelihood);
            let y: Vec<f64> = x.iter().map(|v| a * v + b).collect();
            let ey: Vec<f64> = e.iter().map(|v| a * a * v).collect();
            let h = fit_xd(&y, &ey, &FitOptions { var_floor: 1e-12 * a * a, ..o }).unwrap();
            // Where the errors explain a component's whole spread its ML variance is 0,
            // which EM approaches sublinearly (σ² → σ²(1 − c·σ²) per step): such a fit
            // ends unconverged at max_iter, wherever the iterates were, and is no test of
            // equivariance (measured: about 1 case in 3 at n = 20 with these errors). On
            // the way there `tol` is met while σ still shrinks and the finishing passes
            // run out at max_iter (seen: σ = 0.073 after 2000 passes, 8e-6 apart between
            // the two fits); those are skipped too: only fits that reached the fixed
            // point are compared.
            let settled = |r: &FitResult, unit: f64| r.converged && r.n_iter < o.max_iter && r.model.sds().iter().all(|s| *s > 0.05 * unit);
            prop_assume!(settled(&f, 1.0) && settled(&h, a));
            prop_assert_eq!(f.model.n_components(), h.model.n_components());
            // Parameters to 1e-4: with errors the small-n likelihood is flatter than the
            // plain one's and the finishing passes can stop at their cap before the fixed
            // point (measured: seed 915, n 137, both converged after 411/418 passes,
            // weights and means 8e-6 apart, log-likelihoods equal to 1e-12).
            // Parameters only where the optimum is sharp: a fit that needed ≥ 300 passes
            // met `tol` on a likelihood that is flat along some parameter, which is then
            // determined to ~sqrt(tol/curvature), not to 1e-4 (found by 200-case runs:
            // seed 406, n 267 — an sd 1.4e-4 apart after 1465/1467 passes; seed 907,
            // n 249, a 0.01 — a mean 4e-4 apart after 738/463 passes; log-likelihoods
            // equal to 2e-9 in both). The likelihood maps in every case.
            if f.n_iter < 300 && h.n_iter < 300 {
                for j in 0..f.model.n_components() {
                    let tol = 1e-4 * (1.0 + b.abs() / a);
                    prop_assert!(((h.model.means()[j] - b) / a - f.model.means()[j]).abs() < tol, "mean {j}: {:?} vs {:?}", h.model, f.model);
                    prop_assert!((h.model.sds()[j] / a / f.model.sds()[j] - 1.0).abs() < 1e-4, "sd {j}: {:?} vs {:?}", h.model, f.model);
                    prop_assert!((h.model.weights()[j] - f.model.weights()[j]).abs() < 1e-4);
                }
            }
            prop_assert!((h.log_likelihood - (f.log_likelihood - a.ln())).abs() < 1e-8, "ll {} vs {}", h.log_likelihood + a.ln(), f.log_likelihood);
        }

        /// Hostile finite inputs (huge and zero errors, duplicates, huge values): finite fit.
        #[test]
        fn xd_no_nan(
            v in prop::collection::vec((prop_oneof![-1e6f64..1e6, Just(0.0), Just(1.0), -1e-9f64..1e-9],
                                        prop_oneof![Just(0.0), 0.0f64..1e-12, 0.0f64..10.0, Just(1e300), Just(f64::MAX)]), 1..60),
            k in 1usize..5,
        ) {
            let (x, e): (Vec<f64>, Vec<f64>) = v.into_iter().unzip();
            let o = FitOptions { components: Components::Fixed(k), n_init: 3, max_iter: 200, ..FitOptions::default() };
            let r = fit_xd(&x, &e, &o).unwrap();
            let g = &r.model;
            prop_assert!(r.log_likelihood.is_finite() && r.bic.is_finite());
            prop_assert!(g.weights().iter().chain(g.means()).chain(g.sds()).all(|v| v.is_finite()));
            let rr = refine(&x, Some(&e), g, &o).unwrap();
            prop_assert!(rr.log_likelihood.is_finite());
            let mut post = [0.0; MAX_COMPONENTS];
            for (&xi, &ei) in x.iter().zip(&e) {
                g.posteriors_xd(xi, ei, &mut post);
                prop_assert!(post.iter().all(|p| p.is_finite()));
                prop_assert!(g.log_pdf_xd(xi, ei).is_finite());
            }
        }
    }
}
