//! The live service's online Gaussian mixture on x = ln K.
//!
//! Why: the sorter must classify every event as it arrives and follow slow drifts
//! (temperature, flow, vesicle ageing) without refitting. The model is warmed up by a
//! batch fit ([`super::fit`]) and then updated per event by stochastic approximation
//! (online EM, Cappé & Moulines 2009). Hot path: fixed arrays of
//! [`MAX_COMPONENTS`], **no allocation per event**.
//!
//! # Update rule
//! Per component j the model keeps sufficient statistics in a numerically stable form:
//! a weight statistic `s₀ⱼ` (Σⱼ s₀ⱼ = 1), and the weighted mean `mⱼ` and variance `vⱼ` of
//! x under the responsibilities. For event n (n = 1, 2, …) with responsibilities
//! `rⱼ = P(j | x)` under the current parameters:
//!
//! ```text
//! ρₙ   = max((n₀ + n)^(−α), λ)              step; n₀ = warm-up evidence in events
//! s₀ⱼ ← (1 − ρₙ)·s₀ⱼ + ρₙ·rⱼ
//! ηⱼ   = ρₙ·rⱼ / s₀ⱼ                          (new s₀ⱼ; skipped when s₀ⱼ = 0)
//! mⱼ  ← mⱼ + ηⱼ·(x − mⱼ)
//! vⱼ  ← (1 − ηⱼ)·vⱼ + ηⱼ·(1 − ηⱼ)·(x − mⱼ,old)²
//! ```
//!
//! which is exactly the recursion s ← (1 − ρ)·s + ρ·r·(1, x, x²) on the raw statistics,
//! written without the cancellation of `E[x²] − E[x]²`. With α ∈ (0.5, 1] and λ = 0 this
//! is a Robbins–Monro scheme that converges for a stationary stream (α = 1: the running
//! average over all events since warm-up); λ > 0 keeps a floor on the step so that the
//! model forgets with a memory of about 1/λ events and tracks drift.
//!
//! # Priors and floors (no collapse)
//! The parameters used for classification combine the statistics with a weak
//! conjugate-style prior at the warm-up model (weight w⁰ⱼ, mean μ⁰ⱼ, sd σ⁰ⱼ) of
//! pseudo-count κ (`prior_strength`, in the units of s₀, i.e. fractions of the memory):
//!
//! ```text
//! wⱼ  = (s₀ⱼ + κ·w⁰ⱼ) / (1 + κ)
//! μⱼ  = (s₀ⱼ·mⱼ + κ·μ⁰ⱼ) / (s₀ⱼ + κ)
//! σⱼ² = max([s₀ⱼ·(vⱼ + (mⱼ − μⱼ)²) + κ·(σ⁰ⱼ² + (μ⁰ⱼ − μⱼ)²)] / (s₀ⱼ + κ), var_floor)
//! ```
//!
//! A component that receives no events therefore relaxes to its warm-up position
//! instead of collapsing to a point or drifting to NaN.
//!
//! # Stable labels
//! Component j keeps index j forever: index = warm-up index (the warm-up model is
//! sorted by mean, so label 0 is the warm-up outlier class). If two components' means
//! cross during the run they are **not** re-sorted: a sort decision keyed to a label
//! keeps meaning "the population that started there". [`OnlineGmm::model`] returns a
//! snapshot in label order ([`Gmm::new_labelled`]), which may therefore be unsorted.
//!
//! # Re-seeding
//! A component whose weight statistic stays below `starve_weight` for `starve_patience`
//! consecutive updates is re-seeded at its warm-up mean and sd with weight statistic
//! `reseed_weight`, taken proportionally from the others (Σ s₀ stays 1). Each re-seed
//! is counted ([`OnlineGmm::reseeds`], per component [`OnlineGmm::reseeds_of`]).
//! With λ = 0.002 a component that gets nothing falls below 1e-4 after about
//! ln(w/1e-4)/λ ≈ 3500 events (with the default 5e-4, four times later) and is re-seeded 10 000 updates later: measured 8
//! re-seeds in 10⁵ updates (test `starved_component_is_reseeded`).
//!
//! # Measured behaviour (tests below)
//! Stationary, λ = 0, α = 1: within 0.002 (means) and 0.0004 (weights) of the batch
//! EM fit after 20 000 events. α 0.6, λ 0.002 (the defaults before the refit): noise
//! of a ≈ 500-event memory, up to 0.05 in means and weights; a tenfold jump in K
//! followed within 0.1 in ln K after 750 events.
//!
//! # Defaults: α = 1, λ = 5e-4
//! The live sorter's model is re-anchored by the refit ([`crate::sorter`]'s `refit`)
//! at growing intervals and replaced when its decomposition is wrong, so the online
//! updates only carry it between refits. Their noise sets the class boundaries: with
//! α = 0.6 the step right after a warm-up or a re-anchor is (1000)^(−0.6) ≈ 0.016, a
//! memory of ≈ 60 events, and the weights of a 50/50 mix scatter by ≈ ±0.045 — at the
//! boundary of a 4 % outlier class with a soft class that moves events across and
//! moves the soft class's running K by 2–3 %. α = 1 makes the online model the running
//! average of the events since the model was made (ρ = 1/(n₀ + n)), floored at
//! λ = 5e-4 (memory ≈ 2000 events) for slow drift. Measured on 20 seeds of `mixed`
//! (2000 events, deconvolved, refit and re-anchoring on; `examples/seed_study.rs`):
//! running K within 2 % of the batch on 20/20 seeds (worst 1.9 %) against 19/20
//! (2.3 %) with α 0.6, λ 0.002; lowest agreement with the batch classes 0.977
//! against 0.974.

use super::deconv::DeformObs;
use super::{log_terms, normalise_log, Gmm, MixtureError, MAX_COMPONENTS};

/// Bound on |x| used in the statistics (see [`OnlineGmm::update`]).
pub const X_UPDATE_MAX: f64 = 1e100;

/// Parameters of [`OnlineGmm`]. Defaults in brackets.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OnlineParams {
    /// Step exponent α ∈ (0.5, 1] [1: the running average since the model was made].
    pub alpha: f64,
    /// Step floor λ ∈ [0, 1) [5e-4]: memory ≈ 1/λ events once (n₀ + n)^(−α) < λ.
    pub lambda: f64,
    /// Evidence of the warm-up model in events, n₀ ≥ 1 (default 1000): the first step is
    /// (n₀ + 1)^(−α), so one event cannot overwrite the warm-up.
    pub warmup_events: f64,
    /// Variance floor in x units² (ln(N/m))², > 0 [1e-6].
    pub var_floor: f64,
    /// Prior pseudo-count κ > 0 towards the warm-up model [1e-3].
    pub prior_strength: f64,
    /// Starvation threshold on s₀ⱼ, in (0, 1) [1e-4].
    pub starve_weight: f64,
    /// Updates below the threshold before a re-seed, ≥ 1 [10 000].
    pub starve_patience: u64,
    /// s₀ⱼ given to a re-seeded component, in (starve_weight, 1) [0.01].
    pub reseed_weight: f64,
}

impl Default for OnlineParams {
    fn default() -> Self {
        OnlineParams {
            alpha: 1.0,
            lambda: 5e-4,
            warmup_events: 1000.0,
            var_floor: 1e-6,
            prior_strength: 1e-3,
            starve_weight: 1e-4,
            starve_patience: 10_000,
            reseed_weight: 0.01,
        }
    }
}

impl OnlineParams {
    /// # Errors
    /// [`MixtureError::InvalidOption`] naming the first parameter out of range.
    pub fn validate(&self) -> Result<(), MixtureError> {
        let bad = |name, value, why| Err(MixtureError::InvalidOption { name, value, why });
        if !(self.alpha > 0.5 && self.alpha <= 1.0) {
            return bad("alpha", self.alpha, "must be in (0.5, 1]");
        }
        if !(self.lambda >= 0.0 && self.lambda < 1.0) {
            return bad("lambda", self.lambda, "must be in [0, 1)");
        }
        if !(self.warmup_events.is_finite() && self.warmup_events >= 1.0) {
            return bad(
                "warmup_events",
                self.warmup_events,
                "must be finite and ≥ 1",
            );
        }
        if !(self.var_floor.is_finite() && self.var_floor > 0.0) {
            return bad("var_floor", self.var_floor, "must be finite and > 0");
        }
        if !(self.prior_strength.is_finite() && self.prior_strength > 0.0) {
            return bad(
                "prior_strength",
                self.prior_strength,
                "must be finite and > 0",
            );
        }
        if !(self.starve_weight > 0.0 && self.starve_weight < 1.0) {
            return bad("starve_weight", self.starve_weight, "must be in (0, 1)");
        }
        if self.starve_patience < 1 {
            return bad("starve_patience", 0.0, "must be at least 1");
        }
        if !(self.reseed_weight > self.starve_weight && self.reseed_weight < 1.0) {
            return bad(
                "reseed_weight",
                self.reseed_weight,
                "must be in (starve_weight, 1)",
            );
        }
        Ok(())
    }
}

/// An online 1-D Gaussian mixture with stable labels. See the module docs.
#[derive(Debug, Clone)]
pub struct OnlineGmm {
    k: usize,
    p: OnlineParams,
    // Warm-up (prior) model.
    w0: [f64; MAX_COMPONENTS],
    mu0: [f64; MAX_COMPONENTS],
    sd0: [f64; MAX_COMPONENTS],
    // Statistics.
    s0: [f64; MAX_COMPONENTS],
    m: [f64; MAX_COMPONENTS],
    v: [f64; MAX_COMPONENTS],
    // Effective parameters (cached after each update).
    w: [f64; MAX_COMPONENTS],
    mu: [f64; MAX_COMPONENTS],
    sd: [f64; MAX_COMPONENTS],
    starved_for: [u64; MAX_COMPONENTS],
    reseeds: [u64; MAX_COMPONENTS],
    n: u64,
    skipped: u64,
}

impl OnlineGmm {
    /// `k` components, every number 0 and no update yet: what [`from_model`] and
    /// [`from_state`](Self::from_state) fill in.
    ///
    /// [`from_model`]: Self::from_model
    fn zeroed(k: usize, p: OnlineParams) -> OnlineGmm {
        let z = [0.0; MAX_COMPONENTS];
        OnlineGmm {
            k,
            p,
            w0: z,
            mu0: z,
            sd0: z,
            s0: z,
            m: z,
            v: z,
            w: z,
            mu: z,
            sd: z,
            starved_for: [0; MAX_COMPONENTS],
            reseeds: [0; MAX_COMPONENTS],
            n: 0,
            skipped: 0,
        }
    }

    /// Starts from a warm-up model (labels = its component order).
    ///
    /// # Errors
    /// [`MixtureError::InvalidOption`] from [`OnlineParams::validate`].
    pub fn from_model(model: &Gmm, params: OnlineParams) -> Result<OnlineGmm, MixtureError> {
        params.validate()?;
        let k = model.n_components();
        if k > MAX_COMPONENTS {
            return Err(MixtureError::TooManyComponents(k));
        }
        let mut g = OnlineGmm::zeroed(k, params);
        for j in 0..k {
            g.w0[j] = model.weights()[j];
            g.mu0[j] = model.means()[j];
            g.sd0[j] = model.sds()[j].max(params.var_floor.sqrt());
            g.s0[j] = g.w0[j];
            g.m[j] = g.mu0[j];
            g.v[j] = g.sd0[j] * g.sd0[j];
        }
        g.refresh();
        Ok(g)
    }

    pub fn n_components(&self) -> usize {
        self.k
    }
    /// Events used for updates so far.
    pub fn n_updates(&self) -> u64 {
        self.n
    }
    /// Non-finite x given to [`OnlineGmm::update`] (ignored).
    pub fn skipped(&self) -> u64 {
        self.skipped
    }
    /// Re-seeds of all components so far.
    pub fn reseeds(&self) -> u64 {
        self.reseeds[..self.k].iter().sum()
    }
    /// Re-seeds of component `j` (0 for j out of range).
    pub fn reseeds_of(&self, j: usize) -> u64 {
        if j < self.k {
            self.reseeds[j]
        } else {
            0
        }
    }
    pub fn params(&self) -> &OnlineParams {
        &self.p
    }

    /// The step ρₙ = max((n₀ + n)^(−α), λ) the next update will use.
    pub fn next_step(&self) -> f64 {
        (self.p.warmup_events + (self.n + 1) as f64)
            .powf(-self.p.alpha)
            .max(self.p.lambda)
    }

    /// Recomputes the effective parameters from the statistics and the prior.
    fn refresh(&mut self) {
        let kappa = self.p.prior_strength;
        for j in 0..self.k {
            let s = self.s0[j];
            self.w[j] = (s + kappa * self.w0[j]) / (1.0 + kappa);
            let mu = (s * self.m[j] + kappa * self.mu0[j]) / (s + kappa);
            let var = (s * (self.v[j] + (self.m[j] - mu).powi(2))
                + kappa * (self.sd0[j].powi(2) + (self.mu0[j] - mu).powi(2)))
                / (s + kappa);
            self.mu[j] = mu;
            self.sd[j] = var.max(self.p.var_floor).sqrt();
        }
    }

    /// Posterior P(j | x) into `out[..k]` (the rest set to 0) under the current
    /// parameters; returns the most probable label and its posterior. Finite and
    /// summing to 1 for every finite x (far tails as [`Gmm::log_pdf`]). For a
    /// non-finite x the answer is the current weights (no evidence).
    pub fn posterior(&self, x: f64, out: &mut [f64; MAX_COMPONENTS]) -> (usize, f64) {
        let k = self.k;
        out[k..].iter_mut().for_each(|v| *v = 0.0);
        let arg = if x.is_finite() {
            let m = log_terms(&self.w[..k], &self.mu[..k], &self.sd[..k], x, &mut out[..k]);
            normalise_log(&mut out[..k], m)
        } else {
            out[..k].copy_from_slice(&self.w[..k]);
            let mut a = 0;
            for j in 1..k {
                if out[j] > out[a] {
                    a = j;
                }
            }
            a
        };
        (arg, out[arg])
    }

    /// Posteriors of a censored observation x ≥ `x_floor` (stiff event, ln K only a
    /// lower bound) under the current parameters; returns the most probable label and
    /// its posterior. No allocation. Censored events do not update the model.
    pub fn censored_posterior(
        &self,
        x_floor: f64,
        out: &mut [f64; MAX_COMPONENTS],
    ) -> (usize, f64) {
        let k = self.k;
        out[k..].iter_mut().for_each(|v| *v = 0.0);
        let arg = super::censored_terms(
            &self.w[..k],
            &self.mu[..k],
            &self.sd[..k],
            x_floor,
            &mut out[..k],
        );
        (arg, out[arg])
    }

    /// Updates the model with one event (see the module docs for the rule) and returns
    /// the event's classification *before* the update. A non-finite x is counted in
    /// [`OnlineGmm::skipped`] and changes nothing. For the statistics x is clamped to
    /// ±[`X_UPDATE_MAX`] (= 1e100; ln K beyond is meaningless — the direct law clamps
    /// ln K to ±1e6 — and this keeps (x − m)² and every statistic finite).
    pub fn update(&mut self, x: f64) -> (usize, f64) {
        let mut r = [0.0; MAX_COMPONENTS];
        let cls = self.posterior(x, &mut r);
        if !x.is_finite() {
            self.skipped += 1;
            return cls;
        }
        let x = x.clamp(-X_UPDATE_MAX, X_UPDATE_MAX);
        self.step(&r, &[x; MAX_COMPONENTS], &[0.0; MAX_COMPONENTS]);
        cls
    }

    /// One stochastic-approximation step with responsibilities `r` and, per component,
    /// the event's (posterior) mean `eu` and variance `vu` of x. A plain observation x
    /// has eu = x, vu = 0; a deconvolved one its posterior moments of the true ln K.
    /// Raw-statistics recursion s ← (1 − ρ)·s + ρ·r·(1, E[u], E[u²]), in the
    /// cancellation-free form of the module docs plus the `η·vu` term.
    fn step(
        &mut self,
        r: &[f64; MAX_COMPONENTS],
        eu: &[f64; MAX_COMPONENTS],
        vu: &[f64; MAX_COMPONENTS],
    ) {
        let rho = self.next_step();
        self.n += 1;
        for j in 0..self.k {
            let s = (1.0 - rho) * self.s0[j] + rho * r[j];
            self.s0[j] = s;
            if s > 0.0 {
                let eta = (rho * r[j] / s).min(1.0);
                let d = eu[j].clamp(-X_UPDATE_MAX, X_UPDATE_MAX) - self.m[j];
                self.m[j] += eta * d;
                self.v[j] = (1.0 - eta) * self.v[j] + eta * (1.0 - eta) * d * d + eta * vu[j];
            }
        }
        self.check_starvation();
        self.refresh();
    }

    /// Posteriors of a deconvolved observation (the event's corrected D with its
    /// error; [`super::deconv`]) under the current parameters, which then describe the
    /// **true** ln K of each component. Writes the responsibilities into `q` and the
    /// posterior moments of the event's true ln K per component into `eu`, `vu`;
    /// returns the most probable label and its posterior. No allocation.
    pub fn posterior_deconv(
        &self,
        obs: &DeformObs,
        q: &mut [f64; MAX_COMPONENTS],
        eu: &mut [f64; MAX_COMPONENTS],
        vu: &mut [f64; MAX_COMPONENTS],
    ) -> (usize, f64) {
        let k = self.k;
        q[k..].iter_mut().for_each(|v| *v = 0.0);
        let (arg, _) = super::deconv::posteriors(
            obs,
            &self.w[..k],
            &self.mu[..k],
            &self.sd[..k],
            &mut q[..k],
            &mut eu[..k],
            &mut vu[..k],
        );
        (arg, q[arg])
    }

    /// Updates the model with a deconvolved observation (the E-step of the
    /// deconvolved EM, one event at a time); returns its classification before the
    /// update.
    pub fn update_deconv(&mut self, obs: &DeformObs) -> (usize, f64) {
        let (mut q, mut eu, mut vu) = (
            [0.0; MAX_COMPONENTS],
            [0.0; MAX_COMPONENTS],
            [0.0; MAX_COMPONENTS],
        );
        let cls = self.posterior_deconv(obs, &mut q, &mut eu, &mut vu);
        self.apply_deconv(&q, &eu, &vu);
        cls
    }

    /// The update of [`OnlineGmm::update_deconv`] with the posteriors
    /// [`OnlineGmm::posterior_deconv`] gave under the **current** parameters (the caller
    /// keeps them from classifying the event, so they are not computed twice; the
    /// service checks [`OnlineGmm::n_updates`] to know they are still current).
    /// Non-finite posteriors are counted in [`OnlineGmm::skipped`] and change nothing.
    pub fn apply_deconv(
        &mut self,
        q: &[f64; MAX_COMPONENTS],
        eu: &[f64; MAX_COMPONENTS],
        vu: &[f64; MAX_COMPONENTS],
    ) {
        if q[..self.k]
            .iter()
            .chain(&eu[..self.k])
            .chain(&vu[..self.k])
            .all(|v| v.is_finite())
        {
            self.step(q, eu, vu);
        } else {
            self.skipped += 1;
        }
    }

    fn check_starvation(&mut self) {
        for j in 0..self.k {
            if self.s0[j] < self.p.starve_weight {
                self.starved_for[j] += 1;
            } else {
                self.starved_for[j] = 0;
            }
            if self.starved_for[j] >= self.p.starve_patience && self.k > 1 {
                let others: f64 = (0..self.k).filter(|&i| i != j).map(|i| self.s0[i]).sum();
                let keep = 1.0 - self.p.reseed_weight;
                for i in 0..self.k {
                    if i != j {
                        self.s0[i] *= if others > 0.0 { keep / others } else { 0.0 };
                    }
                }
                if others <= 0.0 {
                    // Cannot happen while Σ s₀ = 1 and s₀ⱼ < starve_weight < 1; kept so
                    // that the weights stay a distribution whatever the arithmetic.
                    for i in 0..self.k {
                        if i != j {
                            self.s0[i] = keep / (self.k - 1) as f64;
                        }
                    }
                }
                self.s0[j] = self.p.reseed_weight;
                self.m[j] = self.mu0[j];
                self.v[j] = self.sd0[j] * self.sd0[j];
                self.starved_for[j] = 0;
                self.reseeds[j] += 1;
            }
        }
    }

    /// The current effective parameters as a [`Gmm`] in **label order** (not sorted).
    pub fn model(&self) -> Gmm {
        Gmm::new_labelled(
            self.w[..self.k].to_vec(),
            self.mu[..self.k].to_vec(),
            self.sd[..self.k].to_vec(),
        )
        .expect("effective weights > 0, sds ≥ √var_floor, means finite")
    }

    /// Current effective weight, mean and sd of label `j` (no allocation).
    pub fn component(&self, j: usize) -> Option<(f64, f64, f64)> {
        (j < self.k).then(|| (self.w[j], self.mu[j], self.sd[j]))
    }
}

/// One component of an [`OnlineState`], by label.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ComponentState {
    /// The component's label (its index, stable for the whole run).
    pub label: usize,
    /// Effective weight, mean and sd of ln K (derived from the rest: written for the
    /// reader; a restore recomputes them and checks they agree).
    pub weight: f64,
    pub mean: f64,
    pub sd: f64,
    /// The warm-up (prior) model: w⁰ⱼ, μ⁰ⱼ, σ⁰ⱼ.
    pub prior_weight: f64,
    pub prior_mean: f64,
    pub prior_sd: f64,
    /// The statistics: s₀ⱼ, mⱼ, vⱼ.
    pub s0: f64,
    pub m: f64,
    pub v: f64,
    /// Consecutive updates with s₀ⱼ below `starve_weight`, and re-seeds so far.
    pub starved_for: u64,
    pub reseeds: u64,
}

/// Everything an [`OnlineGmm`] needs to continue exactly ([`OnlineGmm::state`],
/// [`OnlineGmm::from_state`]); the sorter's state file holds it as `mixture`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OnlineState {
    /// The update parameters the statistics were learned with.
    pub params: OnlineParams,
    /// Updates so far (n in the step ρₙ) and non-finite x skipped.
    pub n_updates: u64,
    pub skipped: u64,
    /// In label order.
    pub components: Vec<ComponentState>,
}

impl OnlineGmm {
    /// The model's full state, to persist.
    pub fn state(&self) -> OnlineState {
        let components = (0..self.k)
            .map(|j| ComponentState {
                label: j,
                weight: self.w[j],
                mean: self.mu[j],
                sd: self.sd[j],
                prior_weight: self.w0[j],
                prior_mean: self.mu0[j],
                prior_sd: self.sd0[j],
                s0: self.s0[j],
                m: self.m[j],
                v: self.v[j],
                starved_for: self.starved_for[j],
                reseeds: self.reseeds[j],
            })
            .collect();
        OnlineState {
            params: self.p,
            n_updates: self.n,
            skipped: self.skipped,
            components,
        }
    }

    /// The model [`OnlineGmm::state`] described: the effective parameters are
    /// recomputed from the statistics and the prior, so every later posterior and
    /// update equals the original's bit for bit. Field-level checks (finite, ranges,
    /// labels) are the caller's ([`crate::sorter::state`] names the field); this
    /// checks the parameters and the component count.
    ///
    /// # Errors
    /// [`MixtureError::InvalidOption`] for the parameters, [`MixtureError::TooManyComponents`]
    /// or [`MixtureError::InvalidModel`] for no component.
    pub fn from_state(s: &OnlineState) -> Result<OnlineGmm, MixtureError> {
        s.params.validate()?;
        let k = s.components.len();
        if k > MAX_COMPONENTS {
            return Err(MixtureError::TooManyComponents(k));
        }
        if k == 0 {
            return Err(MixtureError::InvalidModel(
                "a mixture state without components",
            ));
        }
        let mut g = OnlineGmm::zeroed(k, s.params);
        (g.n, g.skipped) = (s.n_updates, s.skipped);
        for (j, c) in s.components.iter().enumerate() {
            g.w0[j] = c.prior_weight;
            g.mu0[j] = c.prior_mean;
            g.sd0[j] = c.prior_sd;
            g.s0[j] = c.s0;
            g.m[j] = c.m;
            g.v[j] = c.v;
            g.starved_for[j] = c.starved_for;
            g.reseeds[j] = c.reseeds;
        }
        g.refresh();
        Ok(g)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mixture::{fit, FitOptions};
    use crate::rng::Rng;
    use proptest::prelude::*;

    fn draw(r: &mut Rng, w: &[f64], m: &[f64], s: &[f64]) -> f64 {
        let u = r.uniform();
        let mut acc = 0.0;
        for j in 0..w.len() {
            acc += w[j];
            if u < acc || j == w.len() - 1 {
                return m[j] + s[j] * r.normal();
            }
        }
        unreachable!()
    }

    const W2: [f64; 2] = [0.08, 0.92];
    fn m2() -> [f64; 2] {
        [0.06f64.ln(), 0.19f64.ln()]
    }
    const S2: [f64; 2] = [0.6, 0.45];

    /// Stationary stream: warm-up by a batch fit of the first 1000 events, then 20 000
    /// online updates; returns (online model, batch EM fit of all 21 000 events).
    fn stationary(w: &[f64], m: &[f64], s: &[f64], params: OnlineParams, seed: u64) -> (Gmm, Gmm) {
        let mut r = Rng::new(seed);
        let x: Vec<f64> = (0..21_000).map(|_| draw(&mut r, w, m, s)).collect();
        let k = crate::mixture::Components::Fixed(w.len());
        let warm = fit(
            &x[..1000],
            &FitOptions {
                components: k,
                n_init: 3,
                ..FitOptions::default()
            },
        )
        .unwrap()
        .model;
        let mut g = OnlineGmm::from_model(&warm, params).unwrap();
        for &v in &x[1000..] {
            g.update(v);
        }
        let batch = fit(
            &x,
            &FitOptions {
                components: k,
                n_init: 2,
                ..FitOptions::default()
            },
        )
        .unwrap()
        .model;
        (g.model(), batch)
    }

    /// Outliers, DOPC-like and SM/Chol-like vesicles, separated by about 5 sd:
    /// 10 % N(ln 0.02, 0.4), 45 % N(ln 0.19, 0.45), 45 % N(ln 2.7, 0.5).
    fn separated() -> ([f64; 3], [f64; 3], [f64; 3]) {
        (
            [0.10, 0.45, 0.45],
            [0.02f64.ln(), 0.19f64.ln(), 2.7f64.ln()],
            [0.4, 0.45, 0.5],
        )
    }

    /// Without forgetting (λ = 0) and α = 1 (running average since warm-up) the online
    /// model reaches the batch fit: means within 0.05, weights within 0.02, sds within
    /// 10 % (measured: 0.002, 0.0004, 0.5 %). With α = 0.6 (the default before the refit) the step at
    /// n = 20 000 is still ρ = 0.0025 (memory ≈ 400 events), so the estimate carries
    /// Robbins–Monro noise of variance ≈ ρ/2 × (per-event variance): sd ≈ 0.018 for a
    /// weight of 0.45 and ≈ 0.026 for its mean. Bounds there are 3 sd: 0.08 (means),
    /// 0.055 (weights), 20 % (sds); measured 0.025/0.017/11 % (seed 1) and
    /// 0.050/0.048/3 % (seed 2). For stationary accuracy use α = 1, λ = 0.
    #[test]
    fn stationary_converges_to_batch_fit() {
        let (w, m, s) = separated();
        for (alpha, tm, tw, ts) in [(1.0, 0.05, 0.02, 0.1), (0.6, 0.08, 0.055, 0.2)] {
            for seed in [1, 2] {
                let p = OnlineParams {
                    alpha,
                    lambda: 0.0,
                    ..OnlineParams::default()
                };
                let (o, b) = stationary(&w, &m, &s, p, seed);
                let dm = (0..3)
                    .map(|j| (o.means()[j] - b.means()[j]).abs())
                    .fold(0.0, f64::max);
                let dw = (0..3)
                    .map(|j| (o.weights()[j] - b.weights()[j]).abs())
                    .fold(0.0, f64::max);
                let ds = (0..3)
                    .map(|j| (o.sds()[j] / b.sds()[j] - 1.0).abs())
                    .fold(0.0, f64::max);
                eprintln!("alpha {alpha} seed {seed}: max |Δmean| {dm:.4}, |Δweight| {dw:.4}, |Δsd|/sd {ds:.4}");
                assert!(
                    dm < tm && dw < tw && ds < ts,
                    "alpha {alpha} seed {seed}: {o:?} vs {b:?}"
                );
            }
        }
    }

    /// DOPC + 8 % outliers (overlapping: the outlier class is a shoulder of the main
    /// peak). The vesicle mean is tight; the outlier class is weakly identified even in
    /// batch and the online estimate wanders more. Bounds measured (seeds 1–3, α = 1,
    /// λ = 0 and defaults): vesicle mean within 0.02, outlier mean within 0.3,
    /// weights within 0.04.
    #[test]
    fn stationary_dopc_with_outliers() {
        let m2 = m2();
        for (p, seed) in [
            (
                OnlineParams {
                    alpha: 1.0,
                    lambda: 0.0,
                    ..OnlineParams::default()
                },
                1,
            ),
            (OnlineParams::default(), 3),
        ] {
            let (o, b) = stationary(&W2, &m2, &S2, p, seed);
            eprintln!(
                "dopc alpha {} lambda {}: online w {:?} m {:?}; batch w {:?} m {:?}",
                p.alpha,
                p.lambda,
                o.weights(),
                o.means(),
                b.weights(),
                b.means()
            );
            assert!((o.means()[1] - b.means()[1]).abs() < 0.02);
            assert!((o.means()[0] - b.means()[0]).abs() < 0.3);
            assert!((o.weights()[0] - b.weights()[0]).abs() < 0.04);
        }
    }

    /// A drift-following setting (the defaults before the refit re-anchored the live
    /// model): a short memory, so that the online model alone follows a jump.
    fn following() -> OnlineParams {
        OnlineParams {
            alpha: 0.6,
            lambda: 0.002,
            ..OnlineParams::default()
        }
    }

    /// Drift: the vesicle component's K jumps tenfold (ln K + ln 10 = +2.30). With
    /// α 0.6, λ = 0.002 (memory ≈ 500 events) the online mean follows: measured
    /// |error| < 0.1 after 750 events (seed 11; about 1.5/λ), and at most 0.056 from
    /// 2000 events after that on. Asserted: < 3000 events, then < 0.15.
    #[test]
    fn follows_a_tenfold_jump() {
        let mut r = Rng::new(11);
        let m2 = m2();
        let x: Vec<f64> = (0..2000).map(|_| draw(&mut r, &W2, &m2, &S2)).collect();
        let warm = fit(
            &x,
            &FitOptions {
                n_init: 3,
                ..FitOptions::default()
            },
        )
        .unwrap()
        .model;
        let mut g = OnlineGmm::from_model(&warm, following()).unwrap();
        for _ in 0..5000 {
            g.update(draw(&mut r, &W2, &m2, &S2));
        }
        let jumped = [m2[0], m2[1] + 10f64.ln()];
        let mut first_within = None;
        let mut max_err_after = 0.0f64;
        for i in 1..=20_000u64 {
            g.update(draw(&mut r, &W2, &jumped, &S2));
            let err = (g.component(1).unwrap().1 - jumped[1]).abs();
            match first_within {
                None if err < 0.1 => first_within = Some(i),
                Some(f) if i > f + 2000 => max_err_after = max_err_after.max(err),
                _ => {}
            }
        }
        let n = first_within.expect("the mean must follow the jump");
        eprintln!("tenfold jump: |error| < 0.1 after {n} events; max error 2000+ events later {max_err_after}");
        assert!(n < 3000, "took {n} events");
        assert!(max_err_after < 0.15, "stays close: {max_err_after}");
        // The outlier component keeps its label and place.
        assert!((g.component(0).unwrap().1 - m2[0]).abs() < 0.5);
        assert_eq!(g.n_updates(), 25_000);
    }

    /// The outlier component gets no events for 10⁵ updates: no NaN, label 1 still
    /// the vesicles, re-seeds counted.
    #[test]
    fn starved_component_is_reseeded() {
        let warm = Gmm::new(vec![0.1, 0.9], vec![-3.0, -1.5], vec![0.5, 0.4]).unwrap();
        let mut g = OnlineGmm::from_model(&warm, following()).unwrap();
        let mut r = Rng::new(4);
        let mut post = [0.0; MAX_COMPONENTS];
        for _ in 0..100_000 {
            let x = -1.0 + 0.2 * r.normal();
            let (c, p) = g.update(x);
            assert!(p.is_finite());
            assert_eq!(c, 1);
        }
        let m = g.model();
        assert!(m
            .weights()
            .iter()
            .chain(m.means())
            .chain(m.sds())
            .all(|v| v.is_finite()));
        assert!(
            (m.means()[1] - -1.0).abs() < 0.05,
            "vesicles followed: {:?}",
            m.means()
        );
        assert!(g.reseeds_of(0) >= 1, "re-seeds: {}", g.reseeds());
        assert_eq!(g.reseeds_of(1), 0);
        // The starved component is near its warm-up position (re-seeded or relaxed).
        assert!((m.means()[0] - -3.0).abs() < 0.5, "{:?}", m.means());
        let (c, _) = g.posterior(-3.0, &mut post);
        assert_eq!(c, 0);
        eprintln!(
            "starved: {} re-seeds in 1e5 updates, model {:?}",
            g.reseeds(),
            m
        );
    }

    #[test]
    fn degenerate_streams() {
        // All identical, from a single-event warm-up (one component at the floor).
        let warm = fit(&[0.3], &FitOptions::default()).unwrap().model;
        let mut g = OnlineGmm::from_model(&warm, OnlineParams::default()).unwrap();
        for _ in 0..10_000 {
            g.update(0.3);
        }
        let m = g.model();
        assert!((m.means()[0] - 0.3).abs() < 1e-15, "{:?}", m.means());
        assert!(
            (m.sds()[0] - 1e-3).abs() < 1e-9,
            "sd at √var_floor: {}",
            m.sds()[0]
        );
        // More components than distinct values: 3 components, stream of two values.
        let warm = Gmm::new(
            vec![0.2, 0.5, 0.3],
            vec![-1.0, 0.0, 1.0],
            vec![0.3, 0.3, 0.3],
        )
        .unwrap();
        let mut g = OnlineGmm::from_model(&warm, OnlineParams::default()).unwrap();
        for i in 0..50_000 {
            g.update(if i % 2 == 0 { -0.5 } else { 0.5 });
        }
        let m = g.model();
        assert!(m
            .weights()
            .iter()
            .chain(m.means())
            .chain(m.sds())
            .all(|v| v.is_finite()));
        assert!(m.sds().iter().all(|s| *s >= 1e-3 - 1e-15));
        assert!((m.weights().iter().sum::<f64>() - 1.0).abs() < 1e-12);
        // Non-finite x: skipped.
        let n = g.n_updates();
        g.update(f64::NAN);
        g.update(f64::INFINITY);
        assert_eq!((g.n_updates(), g.skipped()), (n, 2));
    }

    #[test]
    fn params_validated() {
        let warm = Gmm::new(vec![1.0], vec![0.0], vec![1.0]).unwrap();
        for p in [
            OnlineParams {
                alpha: 0.5,
                ..OnlineParams::default()
            },
            OnlineParams {
                alpha: 1.1,
                ..OnlineParams::default()
            },
            OnlineParams {
                lambda: -0.1,
                ..OnlineParams::default()
            },
            OnlineParams {
                lambda: 1.0,
                ..OnlineParams::default()
            },
            OnlineParams {
                var_floor: 0.0,
                ..OnlineParams::default()
            },
            OnlineParams {
                prior_strength: 0.0,
                ..OnlineParams::default()
            },
            OnlineParams {
                warmup_events: 0.5,
                ..OnlineParams::default()
            },
            OnlineParams {
                reseed_weight: 1e-5,
                ..OnlineParams::default()
            },
            OnlineParams {
                starve_patience: 0,
                ..OnlineParams::default()
            },
        ] {
            assert!(
                matches!(
                    OnlineGmm::from_model(&warm, p),
                    Err(MixtureError::InvalidOption { .. })
                ),
                "{p:?}"
            );
        }
        // Defaults α = 1, n₀ = 1000: the first step is 1/1001 (above λ = 5e-4).
        let g = OnlineGmm::from_model(&warm, OnlineParams::default()).unwrap();
        assert!((g.next_step() - 1.0 / 1001.0).abs() < 1e-15);
    }

    /// The update rule against the raw-statistics recursion s ← (1−ρ)s + ρ·r·(1, x, x²)
    /// computed independently (one component, r = 1, prior negligible).
    #[test]
    fn update_matches_raw_statistics() {
        let warm = Gmm::new(vec![1.0], vec![2.0], vec![0.5]).unwrap();
        let p = OnlineParams {
            prior_strength: 1e-300,
            lambda: 0.0,
            alpha: 0.6,
            ..OnlineParams::default()
        };
        let mut g = OnlineGmm::from_model(&warm, p).unwrap();
        let (mut s1, mut s2) = (2.0, 0.25 + 4.0);
        let mut r = Rng::new(9);
        for n in 1..=500u64 {
            let x = 2.0 + r.normal();
            let rho = (1000.0 + n as f64).powf(-0.6);
            s1 = (1.0 - rho) * s1 + rho * x;
            s2 = (1.0 - rho) * s2 + rho * x * x;
            g.update(x);
        }
        let (_, mu, sd) = g.component(0).unwrap();
        assert!((mu - s1).abs() < 1e-12);
        assert!((sd * sd - (s2 - s1 * s1)).abs() < 1e-10);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        /// Any finite x (also ±1e300): finite posterior summing to 1; labels in range.
        #[test]
        fn posterior_finite_and_normalised(x in prop::num::f64::NORMAL | prop::num::f64::ZERO | prop::num::f64::SUBNORMAL, stream in prop::collection::vec(-1e3f64..1e3, 0..50)) {
            let warm = Gmm::new(vec![0.1, 0.5, 0.4], vec![-2.5, -1.4, 0.3], vec![0.55, 0.58, 1.17]).unwrap();
            let mut g = OnlineGmm::from_model(&warm, OnlineParams::default()).unwrap();
            for v in stream { g.update(v); }
            let mut out = [0.0; MAX_COMPONENTS];
            for v in [x, 1e300, -1e300, f64::MAX, -f64::MAX] {
                let (c, p) = g.posterior(v, &mut out);
                prop_assert!(out.iter().all(|q| q.is_finite()));
                prop_assert!((out.iter().sum::<f64>() - 1.0).abs() < 1e-12);
                prop_assert!(c < 3 && p == out[c] && p.is_finite());
                g.update(v);
            }
            let m = g.model();
            prop_assert!(m.weights().iter().chain(m.means()).chain(m.sds()).all(|v| v.is_finite()));
        }
    }
}
