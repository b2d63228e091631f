//! The population model of a set of events, fitted and evaluated one way for the
//! batch method (`analyze`), the live warm-up and the live refit, so that "the batch's
//! decomposition" means the same thing everywhere.
//!
//! Two models ([`MixtureKind`]):
//! - **`deconvolved`** (the default): a Gaussian mixture on the vesicles' true ln K,
//!   fitted to each event's measured D with its measurement error ([`super::deconv`]).
//!   Every used event takes part, stiff ones with D ≤ 0 included.
//! - **`plain`**: the paper's Gaussian mixture on the measured ln K of the uncensored
//!   events ([`super::batch`], checked against scikit-learn); censored events get the
//!   censored-likelihood posterior and go to the stiffest class (SCIENCE §6).
//!
//! With `Components::Auto` the number of components is the one with the lowest BIC
//! of the chosen model.

use super::deconv::{self, DeconvOptions, DeformObs};
use super::{fit, Components, FitOptions, Gmm, MixtureError, MAX_COMPONENTS};

/// Which population model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MixtureKind {
    /// The paper's mixture on the measured ln K.
    Plain,
    /// The mixture on the true ln K, deconvolving each event's measurement error.
    #[default]
    Deconvolved,
}

impl MixtureKind {
    pub fn name(self) -> &'static str {
        match self {
            MixtureKind::Plain => "plain",
            MixtureKind::Deconvolved => "deconvolved",
        }
    }
}

impl std::str::FromStr for MixtureKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "plain" => Ok(MixtureKind::Plain),
            "deconvolved" => Ok(MixtureKind::Deconvolved),
            _ => Err(format!(
                "unknown mixture model {s:?}; expected \"deconvolved\" or \"plain\""
            )),
        }
    }
}

/// One used event as the models see it.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FitEvent {
    /// Direct-law ln K (ln N/m); a lower bound when `censored`.
    pub ln_k: f64,
    /// Corrected D below the law's floor.
    pub censored: bool,
    /// The measured D with its error, for the deconvolved model.
    pub obs: DeformObs,
}

/// A fitted population model.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelFit {
    pub kind: MixtureKind,
    /// Components sorted by mean (0 = outlier class).
    pub model: Gmm,
    /// Mean log-likelihood per fitted event (plain: of ln K; deconvolved: of D).
    pub log_likelihood: f64,
    pub bic: f64,
    pub converged: bool,
    /// Events the likelihood is over (plain: the uncensored ones).
    pub n_fit: usize,
    /// (k, BIC) of every candidate fitted.
    pub bic_by_k: Vec<(usize, f64)>,
}

fn uncensored(events: &[FitEvent]) -> Vec<f64> {
    events
        .iter()
        .filter(|e| !e.censored)
        .map(|e| e.ln_k)
        .collect()
}

fn obs(events: &[FitEvent]) -> Vec<DeformObs> {
    events.iter().map(|e| e.obs).collect()
}

/// Fits the model to `events` (multi-start; see the module docs).
///
/// # Errors
/// [`MixtureError::Empty`] when there is nothing to fit (plain: no uncensored event),
/// and the fit's option errors.
pub fn fit_events(
    kind: MixtureKind,
    events: &[FitEvent],
    opts: &FitOptions,
    dopts: &DeconvOptions,
) -> Result<ModelFit, MixtureError> {
    let x = uncensored(events);
    match kind {
        MixtureKind::Plain => {
            let r = fit(&x, opts)?;
            Ok(ModelFit {
                kind,
                model: r.model,
                log_likelihood: r.log_likelihood,
                bic: r.bic,
                converged: r.converged,
                n_fit: x.len(),
                bic_by_k: r.bic_by_k,
            })
        }
        MixtureKind::Deconvolved => {
            opts.validate()?;
            if events.is_empty() {
                return Err(MixtureError::Empty);
            }
            let o = obs(events);
            let ks: Vec<usize> = match opts.components {
                Components::Fixed(k) => vec![k],
                Components::Auto { max } => (1..=max).collect(),
            };
            let mut best: Option<ModelFit> = None;
            let mut table = Vec::new();
            for k in ks {
                let plain = if x.is_empty() {
                    None
                } else {
                    fit(
                        &x,
                        &FitOptions {
                            components: Components::Fixed(k),
                            ..*opts
                        },
                    )
                    .ok()
                    .map(|r| r.model)
                };
                let starts = deconv::default_starts(&o, k, plain.as_ref());
                let r = deconv::fit_from_starts(&o, &starts, dopts)?;
                table.push((r.model.n_components(), r.bic));
                if best.as_ref().is_none_or(|b| r.bic < b.bic) {
                    best = Some(ModelFit {
                        kind,
                        model: r.model,
                        log_likelihood: r.log_likelihood,
                        bic: r.bic,
                        converged: r.converged,
                        n_fit: o.len(),
                        bic_by_k: Vec::new(),
                    });
                }
            }
            let mut b = best.ok_or(MixtureError::NoComponents(0))?;
            b.bic_by_k = table;
            Ok(b)
        }
    }
}

/// The local optimum of the model nearest `start` on `events` (EM from `start` only);
/// the result keeps the start's label order.
///
/// # Errors
/// As [`fit_events`].
pub fn refine_events(
    kind: MixtureKind,
    events: &[FitEvent],
    start: &Gmm,
    opts: &FitOptions,
    dopts: &DeconvOptions,
) -> Result<ModelFit, MixtureError> {
    match kind {
        MixtureKind::Plain => {
            let x = uncensored(events);
            let r = super::batch::refine(&x, None, start, opts)?;
            Ok(ModelFit {
                kind,
                model: r.model,
                log_likelihood: r.log_likelihood,
                bic: r.bic,
                converged: r.converged,
                n_fit: x.len(),
                bic_by_k: Vec::new(),
            })
        }
        MixtureKind::Deconvolved => {
            let o = obs(events);
            let r = deconv::refine(&o, start, dopts)?;
            Ok(ModelFit {
                kind,
                model: r.model,
                log_likelihood: r.log_likelihood,
                bic: r.bic,
                converged: r.converged,
                n_fit: o.len(),
                bic_by_k: Vec::new(),
            })
        }
    }
}

/// One event's log-density under `model`, as the fits count it: plain, ln p(ln K)
/// (a censored event is not part of the plain fit: `None`); deconvolved, ln p(D).
/// No allocation.
pub fn log_density(kind: MixtureKind, model: &Gmm, ev: &FitEvent) -> Option<f64> {
    match kind {
        MixtureKind::Plain if ev.censored => None,
        MixtureKind::Plain => Some(model.log_pdf(ev.ln_k)),
        MixtureKind::Deconvolved => {
            Some(deconv_posteriors(model, ev, &mut [0.0; MAX_COMPONENTS]).1)
        }
    }
}

/// The deconvolved model's posteriors of `ev` into `post[..k]`: (most probable class,
/// the event's log-density ln p(D)). No allocation.
fn deconv_posteriors(model: &Gmm, ev: &FitEvent, post: &mut [f64; MAX_COMPONENTS]) -> (usize, f64) {
    let k = model.n_components();
    let (mut eu, mut vu) = ([0.0; MAX_COMPONENTS], [0.0; MAX_COMPONENTS]);
    deconv::posteriors(
        &ev.obs,
        model.weights(),
        model.means(),
        model.sds(),
        &mut post[..k],
        &mut eu[..k],
        &mut vu[..k],
    )
}

/// Classifies one event under `model`: writes the posteriors into `post[..k]` and
/// returns the most probable class. Plain: a censored event goes to the stiffest class
/// (k − 1) with its censored-likelihood posterior. No allocation.
pub fn classify(
    kind: MixtureKind,
    model: &Gmm,
    ev: &FitEvent,
    post: &mut [f64; MAX_COMPONENTS],
) -> usize {
    let k = model.n_components();
    match kind {
        MixtureKind::Plain if ev.censored => {
            model.censored_posteriors(ev.ln_k, &mut post[..k]);
            k - 1
        }
        MixtureKind::Plain => model.posteriors(ev.ln_k, &mut post[..k]),
        MixtureKind::Deconvolved => deconv_posteriors(model, ev, post).0,
    }
}
