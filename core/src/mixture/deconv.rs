//! The deconvolved mixture: a Gaussian mixture on the vesicles' **true** ln K, fitted
//! to what the camera measured — each event's corrected deformation D with its
//! measurement error — so that a component's sd is the population's heterogeneity and
//! not the pixel grid's.
//!
//! # Why not a mixture on the measured ln K
//! The direct law gives `x = ln K = c − b·ln D` per event, with `b = β·√Â` and
//! `c = ln γ − ln Â + ln(η·Q/L²)` (SCIENCE §5). The measured D carries an additive
//! error ε ~ N(0, s²) (pixelation scatter and shape fluctuation; s ≈ 1e-3 on a
//! 0.34 µm grid, [`crate::physics::resolution`]). Propagated, the error of x is
//! `b·s/D`: 0.05–0.1 for a soft vesicle (D ≈ 0.02), but ≈ 0.5 for a stiff one
//! (D ≈ 0.004), and there it is neither small nor Gaussian: ln is curved over ±s, the
//! measured x is skewed upwards, and about 10 % of the stiff events have D ≤ 0 and no
//! x at all. A plain mixture on x reports sd 0.6–0.75 for a population whose true sd
//! is 0.25–0.30 (issue 15). The Gaussian "extreme deconvolution" on x (each event
//! N(xᵢ; μ, σ² + eᵢ) with eᵢ = (b·s/Dᵢ)²) does not cure it: its eᵢ come from the
//! noisy Dᵢ themselves, so the events that scattered to small D (high x) get the
//! largest errors and the least weight. Measured on 20 000 simulated stiff events
//! (true mean ln K 0.916, sd 0.30): plain mixture mean 0.861, sd 0.758; x-space XD
//! mean 0.594 (−28 % in K), sd 0.289; the model below mean 0.914, sd 0.289.
//!
//! # The model
//! Each event's observation is its corrected deformation dᵢ (any real; D ≤ 0 is an
//! ordinary measurement here, so **no event is censored** in this model). A vesicle of
//! component j has a true ln K `u ~ N(μⱼ, σⱼ²)`; its true deformation is
//! `D(u) = exp((cᵢ − u)/bᵢ)` (the direct law inverted); the camera adds
//! N(0, sᵢ²). The density of the observation under component j is
//!
//! ```text
//! Iᵢⱼ = ∫ N(u; μⱼ, σⱼ²) · N(dᵢ; exp((cᵢ − u)/bᵢ), sᵢ²) du
//!     = ∫ N(v; mᵢⱼ, τᵢⱼ²) · N(dᵢ; eᵛ, sᵢ²) dv,   v = ln D_true = (cᵢ − u)/bᵢ,
//!       mᵢⱼ = (cᵢ − μⱼ)/bᵢ,  τᵢⱼ = σⱼ/bᵢ
//! ```
//!
//! (units: 1/D, a density of the measured deformation), and of the mixture
//! `p(dᵢ) = Σⱼ wⱼ·Iᵢⱼ`. This is extreme deconvolution (Bovy, Hogg & Roweis 2011,
//! Ann. Appl. Stat. 5:657) with the nonlinear measurement model the direct law
//! implies; where the error is small against D it reduces to their Gaussian case with
//! eᵢ = (bᵢ·sᵢ/dᵢ)².
//!
//! # Evaluating the integral
//! Adaptive Gauss–Hermite quadrature (Liu & Pierce 1994): the log integrand
//! `h(v) = −(v − m)²/(2τ²) − (d − eᵛ)²/(2s²)` is maximised by safeguarded Newton steps
//! from the precision-weighted compromise of the prior mode m and the measurement's
//! ln d; with the curvature at the mode, ŝ = (−h'')^(−½), the ten-node rule
//! `I ≈ √2·ŝ·Σₖ ωₖ·e^{tₖ²}·f(v̂ + √2·ŝ·tₖ)` is exact for a Gaussian integrand. One
//! case needs more: a stiff event (d within 6 error sds of 0) under a broad component
//! (τ ≥ 0.7), where the likelihood has a plateau towards D → 0 beside its peak and
//! the posterior can be bimodal; there a banded rule integrates instead (closed-form
//! plateau, composite Gauss–Legendre over the rest, see `banded`). Against
//! brute-force integration (test `quadrature_matches_brute_force`: soft, stiff, very
//! stiff and outlier events, D ≤ 0 included, against five components from σ = 0.02 to
//! 1.2) ln I is within 5e-5 and the posterior moments within 0.1 % (mean) and 2 %
//! (variance). The nodes also give the posterior moments
//! E[u | dᵢ, j] and Var[u | dᵢ, j], which are what EM needs.
//!
//! # EM
//! With responsibilities qᵢⱼ = wⱼIᵢⱼ/p(dᵢ), the M-step of the hierarchical normal
//! model is
//!
//! ```text
//! wⱼ = Σᵢ qᵢⱼ / n,   μⱼ = Σᵢ qᵢⱼ·E[u|i,j] / Σᵢ qᵢⱼ,
//! σⱼ² = max(Σᵢ qᵢⱼ·(Var[u|i,j] + (E[u|i,j] − μⱼ)²) / Σᵢ qᵢⱼ, var_floor)
//! ```
//!
//! accelerated by SQUAREM (Varadhan & Roland 2008, scheme S3, with the usual
//! fall-back to the plain EM step when an extrapolation lowers the likelihood), on
//! the parameters (ln w, μ, ln σ). Starting points: the plain mixture's multi-start
//! optimum on the measured x (a good guess of the decomposition) and an equal-count
//! split of the events ordered by d; the highest likelihood wins. Screening keeps
//! that affordable without changing the answer: every start runs to a loose
//! tolerance and only the best on; a start that comes near an optimum another one
//! already reached stops there (it would reach the same answer); and with many events
//! the starts are screened on a subsample first, so that usually one start alone runs
//! on all events. Each event's and component's Newton search for the quadrature's
//! centre starts from where it ended at the previous EM step.
//!
//! # Polish
//! Near the optimum EM creeps along the likelihood's flat directions (the weight and
//! spread of a weakly identified outlier component): on 20 000-event scenes the last
//! three decades of the tolerance (gain per round 1e-6 → 1e-9) took as many E-steps as
//! everything before. A run to the full tolerance (the best start's, and [`refine`])
//! therefore hands over, once a round gains less than [`POLISH_FROM`], to Newton steps
//! in (μⱼ, ln σⱼ, ln(wⱼ/w₀)), with the gradient and the summed outer products of the
//! events' scores — which the E-step computes from the same posterior moments as the
//! M-step — for the negative Hessian (BHHH). A step is kept only if it does not lose
//! likelihood (else halved, up to three times); the run ends when a kept step gains at
//! most `tol`, its predicted gain ½·gᵀ·B⁻¹·g is below `tol` too, and one EM step from
//! there gains at most `tol` as well (where B overstates the curvature — a few very
//! precise events a model cannot explain — Newton steps shrink while EM still gains).
//! Otherwise — a step longer than 0.1 sd, no step kept, a singular B — EM goes on from
//! where the polish began, with the quadratures' warm starts of then, exactly as if it
//! had not been tried (at a first step that long, it hands over again later). The fixed
//! point is EM's: the zero of the same moment equations. Measured against EM alone to
//! 1e-9 (2 threads), on 20 seeds × 4 scenes of 2000 events and 5 × 4 of 20 000: the
//! likelihood within 2e-8 per event (within 6e-9 except on `drift`, where the
//! two-component model does not fit and EM's own stopping point moves by as much), no
//! run unconverged; E-steps in all (screening included) at 20 000 events 532 instead of
//! 614 (`mixed`), 720/828 (`dopc`), 374/412 (`smchol`), 1316/1400 (`drift`), fit time
//! 1.35 → 0.99 s, 1.33 → 1.04, 1.04 → 1.00 and 3.20 → 2.51 s (five seeds); at 2000
//! events 7–16 % fewer E-steps, `drift` unchanged. `analyze` of a 20 000-event `mixed`
//! file (3 components), in the bench's peers section (medians of five runs alternating
//! with the build before): 0.55 → 0.48 s, and 0.81 → 0.62 s in a run an hour earlier.
//!
//! # Speed
//! The adaptive rule runs four terms at a time in the lanes of one register
//! (`adaptive_lanes`: four events under one component in the E-step, one event's
//! components in [`posteriors`]), with an `exp` the compiler vectorises
//! ([`super::fast_exp`]), and the E-step and [`posteriors`] are compiled a second time
//! for AVX2 and chosen at run time (`avx2_dispatch!`). Every lane does the scalar
//! rule's operations in its order, so all of it is bit-identical to one term at a time
//! (the tests `lanes_are_the_scalar_terms`, `posteriors_lanes_are_the_scalar_ones`,
//! `avx2_sums_are_the_generic_ones`). On 20 000 `mixed` events with 3 components the
//! fit went from 988 to about 400 ms on one thread (`examples/deconv_compare.rs`).
//! The banded rule evaluates its nodes in loops without a carried value, so that they
//! vectorise too: with one component (where half of the events are stiff under a
//! broad component and take it) the fit went from 276 to 140 ms on one thread.

use super::fast_exp::exp;
use super::{Gmm, MixtureError, MAX_COMPONENTS};
use crate::physics::laws::DirectLaw;
use crate::simd::avx2_dispatch;

/// Gauss–Hermite nodes tₖ (physicists', weight e^{−t²}), ten of them.
const GH_T: [f64; 10] = [
    -3.4361591188377374,
    -2.5327316742327897,
    -1.7566836492998816,
    -1.0366108297895136,
    -0.3429013272237046,
    0.3429013272237046,
    1.0366108297895136,
    1.7566836492998816,
    2.5327316742327897,
    3.4361591188377374,
];
/// Gauss–Hermite weights ωₖ (the source of [`GH_LNW`]; the tests check the two agree).
#[cfg_attr(not(test), allow(dead_code))]
const GH_W: [f64; 10] = [
    7.640432855232641e-06,
    0.0013436457467812324,
    0.033874394455481106,
    0.2401386110823147,
    0.6108626337353258,
    0.6108626337353258,
    0.2401386110823147,
    0.033874394455481106,
    0.0013436457467812324,
    7.640432855232641e-06,
];
const LN_2PI: f64 = 1.837_877_066_409_345_5;
/// ln ωₖ + tₖ², the log weights of the adaptive rule (`ln` is not `const`; checked
/// against [`GH_W`] and [`GH_T`] by the test `gauss_hermite_tables`).
const GH_LNW: [f64; 10] = [
    0.025133190025037777,
    -0.19763891922676002,
    -0.29915843207745363,
    -0.35197696374253584,
    -0.3753018469121363,
    -0.3753018469121363,
    -0.35197696374253584,
    -0.29915843207745363,
    -0.19763891922676002,
    0.025133190025037777,
];
/// Smallest measurement sd of D accepted (a zero would make the integrand a delta).
pub const MIN_SD_D: f64 = 1e-6;
/// Range of v = ln D_true the quadrature is confined to (D from e⁻⁴⁰ to e³).
const V_RANGE: (f64, f64) = (-40.0, 3.0);

/// One event as the deconvolved mixture sees it: its corrected deformation, the direct
/// law's per-event constants and the measurement error of D.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DeformObs {
    /// Corrected deformation (dimensionless; any finite real, ≤ 0 included).
    pub d: f64,
    /// b = β·√Â: `ln K = c − b·ln D`.
    pub b: f64,
    /// c = ln γ − ln Â + ln(η·Q/L²) (ln N/m).
    pub c: f64,
    /// sd of the measurement error of D (≥ [`MIN_SD_D`]).
    pub sd_d: f64,
}

impl DeformObs {
    /// The observation of an event of corrected deformation `deform_corrected` and area
    /// `area_um` (µm²) in a channel of width `channel_width_um` (µm), with the
    /// measurement's `ln_scale` ([`crate::physics::laws::ln_scale`]) and the error sd
    /// of D `sd_d` ([`crate::physics::resolution::deform_sd`]). Non-finite inputs give
    /// `None` (the caller rejects such events before).
    pub fn new(
        law: &DirectLaw,
        deform_corrected: f64,
        area_um: f64,
        channel_width_um: f64,
        ln_scale: f64,
        sd_d: f64,
    ) -> Option<DeformObs> {
        let a_hat = area_um / (channel_width_um * channel_width_um);
        if !(deform_corrected.is_finite()
            && a_hat.is_finite()
            && a_hat > 0.0
            && ln_scale.is_finite()
            && sd_d.is_finite())
        {
            return None;
        }
        let b = law.beta * a_hat.sqrt();
        let c = law.gamma.ln() - a_hat.ln() + ln_scale;
        (b > 0.0 && c.is_finite()).then_some(DeformObs {
            d: deform_corrected,
            b,
            c,
            sd_d: sd_d.max(MIN_SD_D),
        })
    }

    /// The direct law's ln K of the measured D, `c − b·ln d`; `None` for d ≤ 0.
    pub fn ln_k_measured(&self) -> Option<f64> {
        (self.d > 0.0).then(|| self.c - self.b * self.d.ln())
    }
}

/// What one component says about one event.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Term {
    /// ln Iᵢⱼ, the log-density of the observed D under the component (ln(1/D units)).
    pub log_like: f64,
    /// E[u | dᵢ, j], the posterior mean of the event's true ln K (ln N/m).
    pub mean_u: f64,
    /// Var[u | dᵢ, j] ((ln N/m)²).
    pub var_u: f64,
}

/// The integral Iᵢⱼ and the posterior moments of u for one event and one component of
/// mean `mu` and sd `sd` (ln N/m). Allocation-free; finite for finite inputs with
/// `sd > 0`.
pub fn component_term(obs: &DeformObs, mu: f64, sd: f64) -> Term {
    let mut cold = f64::NAN;
    raw_term(obs, mu, sd, &mut cold).term(obs)
}

/// A term before its last logarithm: ln Iᵢⱼ = `lmax + ln(lin)` (`lin` > 0, moderate),
/// and the posterior mean and variance of v = ln D_true. The E-step multiplies the
/// `lin`s of an event's components instead of taking their logarithms.
#[derive(Debug, Clone, Copy)]
struct Raw {
    lmax: f64,
    lin: f64,
    mean_v: f64,
    var_v: f64,
}

impl Raw {
    const ZERO: Raw = Raw {
        lmax: 0.0,
        lin: 0.0,
        mean_v: 0.0,
        var_v: 0.0,
    };

    fn term(self, obs: &DeformObs) -> Term {
        Term {
            log_like: self.lmax + self.lin.ln(),
            mean_u: obs.c - obs.b * self.mean_v,
            var_u: obs.b * obs.b * self.var_v,
        }
    }
}

/// [`component_term`] before the logarithm, with the adaptive rule's Newton search
/// started at `*mode` when that is finite (the mode of the same event and component
/// at the previous EM step: one or two Newton steps fewer), and the mode it found
/// written back (unchanged by the banded rule).
fn raw_term(obs: &DeformObs, mu: f64, sd: f64, mode: &mut f64) -> Raw {
    let (m, tau) = prior_v(obs, mu, sd);
    if banded_regime(obs, tau) {
        if let Some(t) = banded(obs, m, tau) {
            return t;
        }
    }
    adaptive(obs, m, tau, mode)
}

/// The component (mean `mu`, sd `sd` of ln K) as a prior on the event's v = ln D:
/// its mean m (confined to [`V_RANGE`]) and sd τ.
#[inline(always)]
fn prior_v(obs: &DeformObs, mu: f64, sd: f64) -> (f64, f64) {
    (
        ((obs.c - mu) / obs.b).clamp(V_RANGE.0, V_RANGE.1),
        (sd / obs.b).max(1e-12),
    )
}

/// Whether [`raw_term`] tries the [`banded`] rule for this event and a prior of sd τ.
#[inline(always)]
fn banded_regime(obs: &DeformObs, tau: f64) -> bool {
    obs.d <= BANDED_BELOW * obs.sd_d && tau >= BANDED_TAU
}

/// Regime of [`banded`]: D within this many error sds of 0 …
const BANDED_BELOW: f64 = 6.0;
/// … and a component at least this wide in v = ln D (narrower ones keep the
/// posterior near one mode: the adaptive rule is within 1e-4 there).
const BANDED_TAU: f64 = 0.7;
/// Gauss–Legendre, four nodes on [−1, 1].
const GL_T: [f64; 4] = [
    -0.8611363115940526,
    -0.33998104358485626,
    0.33998104358485626,
    0.8611363115940526,
];
/// Gauss–Legendre weights (the source of [`GL_LNW`]; the tests check the two agree).
#[cfg_attr(not(test), allow(dead_code))]
const GL_W: [f64; 4] = [
    0.34785484513745357,
    0.6521451548625464,
    0.6521451548625464,
    0.34785484513745357,
];
/// ln of [`GL_W`] (checked by the test `gauss_legendre_tables`).
const GL_LNW: [f64; 4] = [
    -1.0559699978969186,
    -0.4274881116766202,
    -0.4274881116766202,
    -1.0559699978969186,
];

/// ln Φ(z), the standard normal's log CDF.
fn ln_phi_cdf(z: f64) -> f64 {
    super::ln_normal_sf(-z)
}

/// Iᵢⱼ for a stiff event (D within 6 error sds of 0) and a broad component: the
/// likelihood in v then has a plateau at N(d; 0, s²) towards v → −∞ (a true D far
/// below the error is indistinguishable from 0) beside its peak, and the posterior
/// can be bimodal, which one Gauss–Hermite rule around the mode misses (7 % in I on
/// a σ = 1.2 component). Here: the prior's mass below v_lo = ln(0.005·s) times the
/// plateau with its second-order correction in closed form (lognormal partial
/// moments), and composite four-point Gauss–Legendre above it — panels of 1 up to
/// ln(0.2·s), of 0.15 (the likelihood's width s/d ≥ 0.17 here) up to ln(d + 8s),
/// beyond which the likelihood is below e⁻³² of its peak. `None` when the component
/// has no mass in that range (the adaptive rule then answers).
#[inline(always)]
fn banded(obs: &DeformObs, m: f64, tau: f64) -> Option<Raw> {
    let (d, s) = (obs.d, obs.sd_d);
    let v_lo = (0.005 * s).ln();
    let v_mid = (0.2 * s).ln();
    let v_hi = (d.max(0.0) + 8.0 * s).ln();
    let lo = v_lo.max(m - 8.0 * tau);
    let hi = v_hi.min(m + 8.0 * tau);
    // (NaN-safe: a NaN bound also answers None.)
    if lo.partial_cmp(&hi) != Some(std::cmp::Ordering::Less) {
        return None;
    }
    let (it2, is2) = (1.0 / (tau * tau), 1.0 / (s * s));
    let norm = -LN_2PI - tau.ln() - s.ln();
    // The nodes first (v and the log of their weight), then the integrand over all of
    // them in loops without a carried value, which the compiler vectorises (with the
    // `exp` of `fast_exp`); the sums stay in node order.
    let mut vs = [0.0; 128];
    let mut lw = [0.0; 128];
    let mut n = 0;
    // Fine panels about as wide as the likelihood's peak in v (s/d), at least 0.15.
    let fine = (0.8 * s / d.max(s)).max(0.15);
    for (a, z, width, most) in [(lo, hi.min(v_mid), 1.0, 4), (lo.max(v_mid), hi, fine, 28)] {
        if a.partial_cmp(&z) != Some(std::cmp::Ordering::Less) {
            continue;
        }
        let np = (((z - a) / width).ceil() as usize).clamp(1, most);
        let h = (z - a) / np as f64;
        let ln_h = (0.5 * h).ln() + norm;
        for p in 0..np {
            let centre = a + h * (p as f64 + 0.5);
            for q in 0..4 {
                vs[n] = centre + 0.5 * h * GL_T[q];
                lw[n] = ln_h + GL_LNW[q];
                n += 1;
            }
        }
    }
    let (vs, lw) = (&vs[..n], &mut lw[..n]);
    for (l, &v) in lw.iter_mut().zip(vs) {
        let (zv, zd) = (v - m, d - exp(v));
        *l = *l - 0.5 * zv * zv * it2 - 0.5 * zd * zd * is2;
    }
    // The largest log weight, in four running maxima (max is exact: any order gives
    // the same value).
    let mut mx4 = [f64::NEG_INFINITY; 4];
    let mut quads = lw.chunks_exact(4);
    for c in &mut quads {
        for (m4, &l) in mx4.iter_mut().zip(c) {
            *m4 = m4.max(l);
        }
    }
    let mut mx = mx4[0].max(mx4[1]).max(mx4[2].max(mx4[3]));
    for &l in quads.remainder() {
        mx = mx.max(l);
    }
    // The plateau below v_lo, if the component reaches there.
    let tail = (lo == v_lo).then(|| {
        let alpha = (v_lo - m) / tau;
        let ln_cdf = ln_phi_cdf(alpha);
        let ln_l0 = -0.5 * LN_2PI - s.ln() - 0.5 * d * d * is2;
        // L/L0 = exp((2d·t − t²)/(2s²)) with t = eᵛ < 0.005·s: to second order
        // 1 + A₁t + A₂t², and E[tᵏ | v < v_lo] = e^{k·m + k²τ²/2}·Φ(α − kτ)/Φ(α).
        let (a1, a2) = (d * is2, 0.5 * (d * d * is2 * is2 - is2));
        let e1 = (m + 0.5 * tau * tau + ln_phi_cdf(alpha - tau) - ln_cdf).exp();
        let e2 = (2.0 * m + 2.0 * tau * tau + ln_phi_cdf(alpha - 2.0 * tau) - ln_cdf).exp();
        let corr = (1.0 + a1 * e1 + a2 * e2).max(1e-300);
        let mills = (-0.5 * LN_2PI - 0.5 * alpha * alpha - ln_cdf).exp();
        let ev = m - tau * mills;
        let ev2 = m * m + tau * tau - tau * (m + v_lo) * mills;
        (ln_l0 + ln_cdf + corr.ln(), ev, ev2)
    });
    if let Some((lt, _, _)) = tail {
        mx = mx.max(lt);
    }
    let (mut sw, mut s1, mut s2) = (0.0, 0.0, 0.0);
    for l in lw.iter_mut() {
        *l = exp(*l - mx);
    }
    for (&w, &v) in lw.iter().zip(vs) {
        sw += w;
        s1 += w * v;
        s2 += w * v * v;
    }
    if let Some((lt, ev, ev2)) = tail {
        let w = (lt - mx).exp();
        sw += w;
        s1 += w * ev;
        s2 += w * ev2;
    }
    if !(sw > 0.0 && sw.is_finite()) {
        return None;
    }
    let e = s1 / sw;
    let var = (s2 / sw - e * e).max(0.0);
    Some(Raw {
        lmax: mx,
        lin: sw,
        mean_v: e,
        var_v: var,
    })
}

/// Adaptive Gauss–Hermite around the mode of the integrand (module docs); the Newton
/// search starts at `*mode` if finite, and the centre of the rule is written there.
fn adaptive(obs: &DeformObs, m: f64, tau: f64, mode: &mut f64) -> Raw {
    let (d, s) = (obs.d, obs.sd_d);
    let (it2, is2) = (1.0 / (tau * tau), 1.0 / (s * s));
    // Start: the previous mode, else the precision-weighted compromise of the prior
    // mode and ln d.
    let mut v = if mode.is_finite() {
        mode.clamp(V_RANGE.0, V_RANGE.1)
    } else if d > 0.0 {
        let pd = d * d * is2;
        (m * it2 + d.ln() * pd) / (it2 + pd)
    } else {
        m
    };
    let mut h2 = -it2;
    let mut ev_hat = exp(v);
    for _ in 0..30 {
        let e = ev_hat;
        let g = -(v - m) * it2 + (d - e) * e * is2;
        h2 = -it2 + (d * e - 2.0 * e * e) * is2;
        // Where the likelihood is not concave, step with the prior's curvature only.
        let curv = h2.min(-it2);
        let step = (g / -curv).clamp(-2.0, 2.0);
        // The rule needs the mode only to a small fraction of the posterior's width
        // (a Gauss–Hermite rule a little off-centre is still exact for a Gaussian): a
        // step that small is not taken, and the rule is centred at v with the
        // curvature there (one exponential fewer per term).
        // (|step| < 1e-3·sd, squared: no root, no division.)
        if step * step * -curv < 1e-6 {
            break;
        }
        v = (v + step).clamp(V_RANGE.0, V_RANGE.1);
        ev_hat = exp(v);
    }
    let sh = 1.0 / (-h2).max(0.25 * it2).sqrt();
    let base = std::f64::consts::SQRT_2 * sh;
    let mut lw = [0.0; 10];
    let mut vs = [0.0; 10];
    let mut mx = f64::NEG_INFINITY;
    // e^{v_k} = e^{v̂}·e^{±base·t_k}: the nodes are symmetric, so five exponentials
    // serve all ten. The constant −ln 2π − ln τ − ln s + ln base is added at the end
    // (one logarithm instead of three).
    let mut g5 = [0.0; 5];
    for (g, t) in g5.iter_mut().zip(&GH_T[5..]) {
        *g = exp(base * t);
    }
    for (k, &g) in (5..10).zip(&g5) {
        for (kk, e) in [(k, ev_hat * g), (9 - k, ev_hat / g)] {
            let vk = v + base * GH_T[kk];
            let zv = vk - m;
            let zd = d - e;
            lw[kk] = GH_LNW[kk] - 0.5 * zv * zv * it2 - 0.5 * zd * zd * is2;
            vs[kk] = vk;
            if lw[kk] > mx {
                mx = lw[kk];
            }
        }
    }
    for l in lw.iter_mut() {
        *l = exp(*l - mx);
    }
    let (mut sw, mut s1, mut s2) = (0.0, 0.0, 0.0);
    for k in 0..10 {
        let w = lw[k];
        sw += w;
        s1 += w * vs[k];
        s2 += w * vs[k] * vs[k];
    }
    let ev = s1 / sw;
    let vv = (s2 / sw - ev * ev).max(0.0);
    *mode = v;
    Raw {
        lmax: mx - LN_2PI,
        lin: sw * base / (tau * s),
        mean_v: ev,
        var_v: vv,
    }
}

/// Width of [`adaptive_lanes`]: four (event, component) terms at a time, one AVX2
/// register of f64.
const LANES: usize = 4;

/// [`adaptive`] for [`LANES`] terms at once, lane l being event `obs[l]` under a
/// component with `m[l]`, `tau[l]` and the warm start `mode[l]` (updated). Each lane
/// takes exactly the scalar function's operations in its order (a lane whose Newton
/// search has stopped keeps its values while the others go on), so the results are
/// the scalar ones bit for bit (test `lanes_are_the_scalar_terms`); written as loops
/// over the lanes so that the compiler puts them in one vector register.
#[inline(always)]
fn adaptive_lanes(
    obs: [&DeformObs; LANES],
    m: [f64; LANES],
    tau: [f64; LANES],
    mode: &mut [f64; LANES],
) -> [Raw; LANES] {
    const L: usize = LANES;
    let d: [f64; L] = std::array::from_fn(|l| obs[l].d);
    let s: [f64; L] = std::array::from_fn(|l| obs[l].sd_d);
    let it2: [f64; L] = std::array::from_fn(|l| 1.0 / (tau[l] * tau[l]));
    let is2: [f64; L] = std::array::from_fn(|l| 1.0 / (s[l] * s[l]));
    // The start, lane by lane (a logarithm only on a cold start).
    let mut v = [0.0; L];
    for l in 0..L {
        v[l] = if mode[l].is_finite() {
            mode[l].clamp(V_RANGE.0, V_RANGE.1)
        } else if d[l] > 0.0 {
            let pd = d[l] * d[l] * is2[l];
            (m[l] * it2[l] + d[l].ln() * pd) / (it2[l] + pd)
        } else {
            m[l]
        };
    }
    let mut h2: [f64; L] = std::array::from_fn(|l| -it2[l]);
    let mut ev_hat = [0.0; L];
    for l in 0..L {
        ev_hat[l] = exp(v[l]);
    }
    let mut active = [true; L];
    for _ in 0..30 {
        let mut any = false;
        for l in 0..L {
            let e = ev_hat[l];
            let g = -(v[l] - m[l]) * it2[l] + (d[l] - e) * e * is2[l];
            let h = -it2[l] + (d[l] * e - 2.0 * e * e) * is2[l];
            let curv = h.min(-it2[l]);
            let step = (g / -curv).clamp(-2.0, 2.0);
            let go = active[l] && !(step * step * -curv < 1e-6);
            h2[l] = if active[l] { h } else { h2[l] };
            let next = (v[l] + step).clamp(V_RANGE.0, V_RANGE.1);
            v[l] = if go { next } else { v[l] };
            active[l] = go;
            any |= go;
        }
        if !any {
            break;
        }
        for l in 0..L {
            let e = exp(v[l]);
            ev_hat[l] = if active[l] { e } else { ev_hat[l] };
        }
    }
    let base: [f64; L] = std::array::from_fn(|l| {
        let sh = 1.0 / (-h2[l]).max(0.25 * it2[l]).sqrt();
        std::f64::consts::SQRT_2 * sh
    });
    let mut g5 = [[0.0; L]; 5];
    for (g, t) in g5.iter_mut().zip(&GH_T[5..]) {
        for l in 0..L {
            g[l] = exp(base[l] * t);
        }
    }
    let mut lw = [[0.0; L]; 10];
    let mut vs = [[0.0; L]; 10];
    let mut mx = [f64::NEG_INFINITY; L];
    for (k, g) in (5..10).zip(&g5) {
        for (kk, up) in [(k, true), (9 - k, false)] {
            for l in 0..L {
                let e = if up {
                    ev_hat[l] * g[l]
                } else {
                    ev_hat[l] / g[l]
                };
                let vk = v[l] + base[l] * GH_T[kk];
                let zv = vk - m[l];
                let zd = d[l] - e;
                let w = GH_LNW[kk] - 0.5 * zv * zv * it2[l] - 0.5 * zd * zd * is2[l];
                lw[kk][l] = w;
                vs[kk][l] = vk;
                mx[l] = if w > mx[l] { w } else { mx[l] };
            }
        }
    }
    for row in lw.iter_mut() {
        for l in 0..L {
            row[l] = exp(row[l] - mx[l]);
        }
    }
    let (mut sw, mut s1, mut s2) = ([0.0; L], [0.0; L], [0.0; L]);
    for k in 0..10 {
        for l in 0..L {
            let w = lw[k][l];
            sw[l] += w;
            s1[l] += w * vs[k][l];
            s2[l] += w * vs[k][l] * vs[k][l];
        }
    }
    *mode = v;
    std::array::from_fn(|l| {
        let ev = s1[l] / sw[l];
        Raw {
            lmax: mx[l] - LN_2PI,
            lin: sw[l] * base[l] / (tau[l] * s[l]),
            mean_v: ev,
            var_v: (s2[l] / sw[l] - ev * ev).max(0.0),
        }
    })
}

avx2_dispatch! {
    /// Posteriors of one event under a mixture (weights, means, sds of true ln K, in
    /// label order): writes qⱼ into `q[..k]`, the posterior moments into `mean_u[..k]`
    /// and `var_u[..k]`; returns (most probable label, ln p(d)). Allocation-free.
    pub fn posteriors / posteriors_avx2 / posteriors_generic(
        obs: &DeformObs,
        w: &[f64],
        mu: &[f64],
        sd: &[f64],
        q: &mut [f64],
        mean_u: &mut [f64],
        var_u: &mut [f64],
    ) -> (usize, f64) {
        let k = w.len();
        let mut ln_w = [0.0; MAX_COMPONENTS];
        let mut modes = [f64::NAN; MAX_COMPONENTS];
        for j in 0..k {
            ln_w[j] = w[j].ln();
        }
        let comps = Comps {
            w,
            ln_w: &ln_w[..k],
            mu,
            sd,
        };
        posteriors_warm(obs, &comps, q, mean_u, var_u, &mut modes[..k])
    }
}

/// A mixture as the E-step reads it: weights with their logarithms, means, sds.
struct Comps<'a> {
    w: &'a [f64],
    ln_w: &'a [f64],
    mu: &'a [f64],
    sd: &'a [f64],
}

/// [`posteriors`] with the weights' logarithms given and each component's Newton
/// search warm-started from `modes[j]` (updated; see [`raw_term`]).
#[inline(always)]
fn posteriors_warm(
    obs: &DeformObs,
    c: &Comps,
    q: &mut [f64],
    mean_u: &mut [f64],
    var_u: &mut [f64],
    modes: &mut [f64],
) -> (usize, f64) {
    let k = c.w.len();
    let mut raws = [Raw::ZERO; MAX_COMPONENTS];
    // `raw_term` of every component, the adaptive ones four at a time.
    raw_terms(k, |j| (obs, c.mu[j], c.sd[j], j), &mut raws, modes);
    combine(obs, c, &raws[..k], q, mean_u, var_u)
}

/// The posteriors of one event from its components' raw terms (`raws[j]` of
/// component j): as [`posteriors_warm`] returns them.
#[inline(always)]
fn combine(
    obs: &DeformObs,
    c: &Comps,
    raws: &[Raw],
    q: &mut [f64],
    mean_u: &mut [f64],
    var_u: &mut [f64],
) -> (usize, f64) {
    let k = c.w.len();
    let mut lin = [0.0; MAX_COMPONENTS];
    let mut mx = f64::NEG_INFINITY;
    for j in 0..k {
        let r = raws[j];
        q[j] = c.ln_w[j] + r.lmax;
        lin[j] = r.lin;
        mean_u[j] = obs.c - obs.b * r.mean_v;
        var_u[j] = obs.b * obs.b * r.var_v;
        mx = mx.max(q[j]);
    }
    // qⱼ ∝ wⱼ·Iᵢⱼ = e^{ln wⱼ + lmaxⱼ − mx}·linⱼ: one logarithm per event (for ln p).
    if mx.is_finite() {
        let mut sum = 0.0;
        let mut e = [0.0; MAX_COMPONENTS];
        for j in 0..k {
            e[j] = exp(q[j] - mx) * lin[j];
            sum += e[j];
        }
        if sum > 0.0 && sum.is_finite() {
            let mut arg = 0;
            for j in 0..k {
                q[j] = e[j] / sum;
                if q[j] > q[arg] {
                    arg = j;
                }
            }
            return (arg, mx + sum.ln());
        }
        // (A `lin` out of range: the log-space form below.)
        for j in 0..k {
            q[j] += lin[j].ln();
        }
        mx = q[..k].iter().copied().fold(f64::NEG_INFINITY, f64::max);
    }
    if !mx.is_finite() {
        // No component can have produced this observation (every integral
        // underflowed): no evidence, so the weights are the posterior, and the
        // log-density is a finite stand-in for −∞.
        let tw: f64 = c.w.iter().sum();
        let mut arg = 0;
        for j in 0..k {
            q[j] = c.w[j] / tw;
            if q[j] > q[arg] {
                arg = j;
            }
            if !(mean_u[j].is_finite() && var_u[j].is_finite()) {
                (mean_u[j], var_u[j]) = (c.mu[j], c.sd[j] * c.sd[j]);
            }
        }
        return (arg, -1e300);
    }
    let mut sum = 0.0;
    for v in q[..k].iter_mut() {
        *v = (*v - mx).exp();
        sum += *v;
    }
    let mut arg = 0;
    for j in 0..k {
        q[j] /= sum;
        if q[j] > q[arg] {
            arg = j;
        }
    }
    (arg, mx + sum.ln())
}

/// Options of the deconvolved fit. Defaults: `tol` 1e-9 (change of the mean
/// log-likelihood per event, nats), `max_iter` 3000 E-steps, `var_floor` 1e-4
/// ((ln N/m)²: sd ≥ 0.01), `polish` on, `threads` 1.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DeconvOptions {
    pub tol: f64,
    pub max_iter: usize,
    pub var_floor: f64,
    /// Whether a run to `tol` (not the screening) finishes with Newton steps once EM's
    /// gain per round is below [`POLISH_FROM`] (module docs, "Polish"). Off: EM with
    /// SQUAREM all the way, as before the polish existed (for comparisons).
    pub polish: bool,
    /// Threads of the E-step (the batch analysis uses the machine's cores; the live
    /// sorter's warm-up and refit stay on one, beside the sort path). The fit is the
    /// same for any number: the E-step's sums are taken over fixed blocks of
    /// [`E_BLOCK`] events and added in block order. Not part of a config file.
    #[serde(skip)]
    pub threads: usize,
}

impl Default for DeconvOptions {
    fn default() -> Self {
        DeconvOptions {
            tol: 1e-9,
            max_iter: 3000,
            var_floor: 1e-4,
            polish: true,
            threads: 1,
        }
    }
}

/// A deconvolved fit.
#[derive(Debug, Clone, PartialEq)]
pub struct DeconvFit {
    /// Components of the true ln K; sorted by mean for [`fit_from_starts`], in the start's label
    /// order for [`refine`].
    pub model: Gmm,
    /// Mean log-likelihood per event of the observed D (nats, ln(1/D units)).
    pub log_likelihood: f64,
    /// `−2·n·log_likelihood + (3k − 1)·ln n`.
    pub bic: f64,
    /// E-steps taken, over all starts (a SQUAREM cycle counts its three, a Newton step of
    /// the polish one per trial point).
    pub n_iter: usize,
    pub converged: bool,
    pub n_events: usize,
}

#[derive(Clone, Copy)]
struct P {
    k: usize,
    w: [f64; MAX_COMPONENTS],
    m: [f64; MAX_COMPONENTS],
    s: [f64; MAX_COMPONENTS],
}

impl P {
    fn from_gmm(g: &Gmm, floor: f64) -> P {
        let mut p = P {
            k: g.n_components(),
            w: [0.0; MAX_COMPONENTS],
            m: [0.0; MAX_COMPONENTS],
            s: [0.0; MAX_COMPONENTS],
        };
        for j in 0..p.k {
            p.w[j] = g.weights()[j];
            p.m[j] = g.means()[j];
            p.s[j] = g.sds()[j].max(floor.sqrt());
        }
        p
    }
    /// `lam`·`d` added to the parameters of [`Scores`] (μⱼ, ln σⱼ, ln(wⱼ/w₀)), the sds
    /// kept at the floor, the weights ≥ 1e-300 and normalised; `None` when not finite.
    fn newton_moved(&self, d: &[f64; MAX_PARAMS], lam: f64, floor: f64) -> Option<P> {
        let k = self.k;
        let mut t = *self;
        let mut logit = [0.0; MAX_COMPONENTS];
        for j in 0..k {
            t.m[j] = self.m[j] + lam * d[j];
            t.s[j] = (self.s[j].ln() + lam * d[k + j])
                .clamp(-300.0, 300.0)
                .exp()
                .max(floor.sqrt());
        }
        for j in 1..k {
            logit[j] = (self.w[j] / self.w[0]).ln() + lam * d[2 * k + j - 1];
        }
        let mx = logit[..k].iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let mut tw = 0.0;
        for (w, l) in t.w[..k].iter_mut().zip(&logit[..k]) {
            *w = (l - mx).exp().max(1e-300);
            tw += *w;
        }
        if !(tw.is_finite() && tw > 0.0)
            || t.m[..k].iter().any(|m| !m.is_finite())
            || t.s[..k].iter().any(|s| !s.is_finite())
        {
            return None;
        }
        t.w[..k].iter_mut().for_each(|w| *w /= tw);
        Some(t)
    }

    /// (ln w, μ, ln σ) as a flat vector for SQUAREM.
    fn to_vec(self, out: &mut [f64; 3 * MAX_COMPONENTS]) {
        for j in 0..self.k {
            out[3 * j] = self.w[j].ln();
            out[3 * j + 1] = self.m[j];
            out[3 * j + 2] = self.s[j].ln();
        }
    }
    fn from_vec(k: usize, v: &[f64; 3 * MAX_COMPONENTS], floor: f64) -> Option<P> {
        let mut p = P {
            k,
            w: [0.0; MAX_COMPONENTS],
            m: [0.0; MAX_COMPONENTS],
            s: [0.0; MAX_COMPONENTS],
        };
        let mut tw = 0.0;
        for j in 0..k {
            p.w[j] = v[3 * j].clamp(-700.0, 0.0).exp();
            p.m[j] = v[3 * j + 1];
            p.s[j] = v[3 * j + 2].clamp(-300.0, 300.0).exp().max(floor.sqrt());
            tw += p.w[j];
        }
        if !(tw.is_finite() && tw > 0.0) || p.m[..k].iter().any(|m| !m.is_finite()) {
            return None;
        }
        p.w[..k].iter_mut().for_each(|w| *w /= tw);
        Some(p)
    }
}

/// Events per block of the E-step: each block's sums are taken in event order and
/// the blocks' added in block order, whatever the number of threads.
///
/// Small enough that the subsample screening of [`fit_from_starts`] (about 2000
/// events) splits evenly over threads: with blocks of 1024 a 2084-event subsample was
/// blocks of 1024, 1024 and 36 events, and on two threads one of them did 98 % of the
/// work (on 20 000 `mixed` events the screening took 100–115 ms on one thread and on
/// two alike; with 256, 65–73 ms on two).
pub const E_BLOCK: usize = 256;

/// The E-step's sums over some events: Σq, Σq·E[u], Σq·(Var + E²[u]) per component
/// and Σ ln p(d); and, for the polish, the events' scores summed ([`Scores`]).
#[derive(Clone, Copy)]
struct Sums {
    n: [f64; MAX_COMPONENTS],
    s1: [f64; MAX_COMPONENTS],
    s2: [f64; MAX_COMPONENTS],
    ll: f64,
    scores: Scores,
}

/// Free parameters of the polish for k components: μⱼ (k), ln σⱼ (k) and the logits
/// ln(wⱼ/w₀) for j ≥ 1 (k − 1).
const MAX_PARAMS: usize = 3 * MAX_COMPONENTS - 1;

/// Σᵢ sᵢ and Σᵢ sᵢ·sᵢᵀ over events, sᵢ the gradient of ln p(dᵢ) in the polish's
/// parameters ([`MAX_PARAMS`]; the lower triangle of the outer products, row-major
/// np×np in the first np² entries). Σ sᵢ is the gradient of the log-likelihood, and
/// Σ sᵢ·sᵢᵀ estimates its negative Hessian (the information, BHHH).
#[derive(Clone, Copy)]
struct Scores {
    g: [f64; MAX_PARAMS],
    b: [f64; MAX_PARAMS * MAX_PARAMS],
}

impl Scores {
    const ZERO: Scores = Scores {
        g: [0.0; MAX_PARAMS],
        b: [0.0; MAX_PARAMS * MAX_PARAMS],
    };

    /// Adds one event's score from its responsibilities `q`, posterior means `eu` and
    /// variances `vu` under `c` (`inv_var[j]` = 1/σⱼ²):
    /// ∂ ln p/∂μⱼ = qⱼ·(E[u|j] − μⱼ)/σⱼ², ∂ ln p/∂ ln σⱼ = qⱼ·((Var[u|j] + (E[u|j] − μⱼ)²)/σⱼ² − 1),
    /// ∂ ln p/∂ ln(wⱼ/w₀) = qⱼ − wⱼ.
    #[inline(always)]
    fn add_event(&mut self, c: &Comps, inv_var: &[f64], q: &[f64], eu: &[f64], vu: &[f64]) {
        let k = q.len();
        let np = 3 * k - 1;
        let mut sc = [0.0; MAX_PARAMS];
        for j in 0..k {
            let z = eu[j] - c.mu[j];
            sc[j] = q[j] * z * inv_var[j];
            sc[k + j] = q[j] * ((vu[j] + z * z) * inv_var[j] - 1.0);
        }
        for j in 1..k {
            sc[2 * k + j - 1] = q[j] - c.w[j];
        }
        for a in 0..np {
            self.g[a] += sc[a];
            let row = &mut self.b[a * np..a * np + a + 1];
            for (b, &s) in row.iter_mut().zip(&sc[..=a]) {
                *b += sc[a] * s;
            }
        }
    }

    fn add(&mut self, o: &Scores, k: usize) {
        let np = 3 * k - 1;
        for (a, b) in self.g[..np].iter_mut().zip(&o.g[..np]) {
            *a += b;
        }
        for (a, b) in self.b[..np * np].iter_mut().zip(&o.b[..np * np]) {
            *a += b;
        }
    }
}

impl Sums {
    const ZERO: Sums = Sums {
        n: [0.0; MAX_COMPONENTS],
        s1: [0.0; MAX_COMPONENTS],
        s2: [0.0; MAX_COMPONENTS],
        ll: 0.0,
        scores: Scores::ZERO,
    };

    /// Adds one event: its log-density `lp` and, for each of the k components, its
    /// responsibility `q[j]` and posterior mean `eu[j]` and variance `vu[j]`. The raw
    /// second moment Σ q·(Var + E²) is kept and centred at the end (the means are O(1)
    /// and the variances ≥ 1e-4, so no cancellation to speak of); two passes over the
    /// events would need the moments twice.
    #[inline(always)]
    fn add_event(&mut self, lp: f64, q: &[f64], eu: &[f64], vu: &[f64]) {
        self.ll += lp;
        for j in 0..q.len() {
            self.n[j] += q[j];
            self.s1[j] += q[j] * eu[j];
            self.s2[j] += q[j] * (vu[j] + eu[j] * eu[j]);
        }
    }

    fn add(&mut self, o: &Sums, k: usize, scores: bool) {
        for j in 0..k {
            self.n[j] += o.n[j];
            self.s1[j] += o.s1[j];
            self.s2[j] += o.s2[j];
        }
        self.ll += o.ll;
        if scores {
            self.scores.add(&o.scores, k);
        }
    }
}

/// One EM step from `p` on `threads` threads (`scratch`: one [`Sums`] per block, reused
/// across steps; `modes`: each event's and component's last quadrature centre,
/// `modes[i·k + j]`, updated); returns the new parameters and the mean log-likelihood
/// of `p`, and writes the events' [`Scores`] at `p` to `scores` when given.
fn em_step(
    obs: &[DeformObs],
    p: &P,
    floor: f64,
    threads: usize,
    scratch: &mut [Sums],
    modes: &mut [f64],
    scores: Option<&mut Scores>,
) -> (P, f64) {
    let with_scores = scores.is_some();
    let k = p.k;
    let blocks = obs.len().div_ceil(E_BLOCK);
    let scratch = &mut scratch[..blocks];
    let threads = threads.clamp(1, blocks.max(1));
    let mut ln_w = [0.0; MAX_COMPONENTS];
    for (l, w) in ln_w.iter_mut().zip(&p.w[..k]) {
        *l = w.ln();
    }
    let comps = Comps {
        w: &p.w[..k],
        ln_w: &ln_w[..k],
        mu: &p.m[..k],
        sd: &p.s[..k],
    };
    let comps = &comps;
    // One run of whole blocks into its slots of `scratch`.
    let run = |evs: &[DeformObs], modes: &mut [f64], outs: &mut [Sums]| {
        for ((b, md), out) in evs
            .chunks(E_BLOCK)
            .zip(modes.chunks_mut(E_BLOCK * k))
            .zip(outs.iter_mut())
        {
            *out = block_sums(b, comps, md, with_scores);
        }
    };
    if threads == 1 {
        run(obs, modes, scratch);
    } else {
        // Contiguous runs of blocks per thread, about n/threads events each (whole
        // blocks: the run of thread t ends at the block boundary nearest to
        // (t+1)·n/threads); the calling thread takes the first.
        std::thread::scope(|sc| {
            let (mut evs, mut md, mut outs) = (obs, &mut *modes, &mut *scratch);
            let mut first = None;
            let mut done = 0;
            for t in 0..threads {
                let end = if t + 1 == threads {
                    blocks
                } else {
                    (((t + 1) * obs.len() / threads + E_BLOCK / 2) / E_BLOCK).clamp(done, blocks)
                };
                let ne = ((end - done) * E_BLOCK).min(evs.len());
                let (e, e_rest) = evs.split_at(ne);
                let (m, m_rest) = md.split_at_mut(ne * k);
                let (o, o_rest) = outs.split_at_mut(end - done);
                (evs, md, outs, done) = (e_rest, m_rest, o_rest, end);
                if t == 0 {
                    first = Some((e, m, o));
                } else if !e.is_empty() {
                    sc.spawn(move || run(e, m, o));
                }
            }
            if let Some((e, m, o)) = first {
                run(e, m, o);
            }
        });
    }
    let mut t = Sums {
        n: [1e-300; MAX_COMPONENTS],
        ..Sums::ZERO
    };
    for b in scratch.iter() {
        t.add(b, k, with_scores);
    }
    if let Some(sc) = scores {
        *sc = t.scores;
    }
    let tot: f64 = t.n[..k].iter().sum();
    let mut out = *p;
    for j in 0..k {
        let m = t.s1[j] / t.n[j];
        out.m[j] = m;
        out.s[j] = (t.s2[j] / t.n[j] - m * m).max(floor).sqrt();
        out.w[j] = (t.n[j] / tot).max(1e-300);
    }
    (out, t.ll / obs.len() as f64)
}

avx2_dispatch! {
    /// The E-step's sums over `obs` under `c`, in event order (`modes`: as in [`em_step`],
    /// for these events), with the events' [`Scores`] when `scores`.
    ///
    /// On x86-64 with AVX2 the same code compiled for it: its loops over a rule's nodes
    /// (the exponentials of [`super::fast_exp`]) run four lanes wide instead of two. The
    /// arithmetic is the same operation for operation (no fused multiply–add, no
    /// reassociation), so both give bit-identical sums (test `avx2_sums_are_the_generic_ones`).
    fn block_sums / block_sums_avx2 / block_sums_generic(
        obs: &[DeformObs],
        c: &Comps,
        modes: &mut [f64],
        scores: bool,
    ) -> Sums {
        let k = c.w.len();
        let mut inv_var = [0.0; MAX_COMPONENTS];
        for (v, s) in inv_var.iter_mut().zip(c.sd) {
            *v = 1.0 / (s * s);
        }
        let mut q = [0.0; MAX_COMPONENTS];
        let mut eu = [0.0; MAX_COMPONENTS];
        let mut vu = [0.0; MAX_COMPONENTS];
        let mut acc = Sums::ZERO;
        // The terms of SUB events at a time, component by component, four adaptive ones
        // per call of `adaptive_lanes` (the banded ones one by one); then the events'
        // posteriors in event order, as `posteriors_warm` would give them.
        const SUB: usize = 64;
        let mut raws = [Raw::ZERO; SUB * MAX_COMPONENTS];
        for (evs, md) in obs.chunks(SUB).zip(modes.chunks_mut(SUB * k)) {
            for j in 0..k {
                let (mu, sd) = (c.mu[j], c.sd[j]);
                raw_terms(evs.len(), |i| (&evs[i], mu, sd, i * k + j), &mut raws, md);
            }
            for i in 0..evs.len() {
                let r = &raws[i * k..(i + 1) * k];
                let (_, lp) = combine(&evs[i], c, r, &mut q[..k], &mut eu[..k], &mut vu[..k]);
                acc.add_event(lp, &q[..k], &eu[..k], &vu[..k]);
                if scores {
                    acc.scores.add_event(c, &inv_var[..k], &q[..k], &eu[..k], &vu[..k]);
                }
            }
        }
        acc
    }
}

/// [`raw_term`] of the terms `0..count`, the adaptive ones four at a time: `term(t)`
/// is term t's event, the mean and sd of its component, and its slot in `raws` and
/// `modes` (which get its raw term and, from the adaptive rule, its mode).
#[inline(always)]
fn raw_terms<'o>(
    count: usize,
    term: impl Fn(usize) -> (&'o DeformObs, f64, f64, usize),
    raws: &mut [Raw],
    modes: &mut [f64],
) {
    let mut lane = [0usize; LANES];
    let mut nl = 0;
    for t in 0..count {
        let (o, mu, sd, slot) = term(t);
        let (m, tau) = prior_v(o, mu, sd);
        if banded_regime(o, tau) {
            if let Some(r) = banded(o, m, tau) {
                raws[slot] = r;
                continue;
            }
        }
        lane[nl] = t;
        nl += 1;
        if nl == LANES {
            lanes_into(&lane, nl, &term, raws, modes);
            nl = 0;
        }
    }
    if nl > 0 {
        lanes_into(&lane, nl, &term, raws, modes);
    }
}

/// [`adaptive_lanes`] for the terms `lane[..nl]`: `term(t)` is term t's event, the
/// mean and sd of its component, and its slot in `raws` and `modes` (which get its raw
/// term and mode). Lanes past `nl` repeat the first term; their results are dropped.
#[inline(always)]
fn lanes_into<'o>(
    lane: &[usize; LANES],
    nl: usize,
    term: impl Fn(usize) -> (&'o DeformObs, f64, f64, usize),
    raws: &mut [Raw],
    modes: &mut [f64],
) {
    let t: [(&DeformObs, f64, f64, usize); LANES] =
        std::array::from_fn(|l| term(lane[if l < nl { l } else { 0 }]));
    let pv: [(f64, f64); LANES] = std::array::from_fn(|l| prior_v(t[l].0, t[l].1, t[l].2));
    let mut mode: [f64; LANES] = std::array::from_fn(|l| modes[t[l].3]);
    let r = adaptive_lanes(
        std::array::from_fn(|l| t[l].0),
        std::array::from_fn(|l| pv[l].0),
        std::array::from_fn(|l| pv[l].1),
        &mut mode,
    );
    for l in 0..nl {
        raws[t[l].3] = r[l];
        modes[t[l].3] = mode[l];
    }
}

/// How a run of EM ended.
struct EmRun {
    p: P,
    /// Mean log-likelihood at `p`.
    ll: f64,
    steps: usize,
    converged: bool,
    /// Stopped because it came near an optimum already found (see [`near`]).
    merged: bool,
}

/// EM with SQUAREM from `p` to convergence: a round's gain in mean log-likelihood
/// within `opts.tol` — with `strict`, of a round whose extrapolation was kept (or not
/// tried). Where the likelihood has a flat ridge (two components sharing one
/// population) a rejected extrapolation leaves a round of plain EM, which creeps
/// along the ridge at about the tolerance with 1e-6 nats still to go: where the fit
/// stopped then was chance. With `known` (optima other starts reached, with their
/// likelihoods) the run stops early, `merged`, once its parameters are [`near`] one
/// of them at a lower likelihood: it is on its way to an answer already known, and
/// finishing it would only pay again for that answer.
///
/// A `strict` run with `opts.polish` (and a `tol` below [`POLISH_FROM`]) hands over to
/// [`newton`] once a round gains less than [`POLISH_FROM`]; if the Newton steps stall,
/// EM goes on from where they began, without polishing again.
fn run_em(
    obs: &[DeformObs],
    mut p: P,
    opts: &DeconvOptions,
    strict: bool,
    known: &[(P, f64)],
) -> EmRun {
    let k = p.k;
    let mut scratch = vec![Sums::ZERO; obs.len().div_ceil(E_BLOCK)];
    let mut modes = vec![f64::NAN; obs.len() * k];
    let mut steps = 0;
    let mut prev_ll = f64::NEG_INFINITY;
    let mut rejected = false;
    let mut polish = strict && opts.polish && opts.tol < POLISH_FROM;
    let mut scores = Scores::ZERO;
    // The warm starts where a polish began, put back if it stalls.
    let mut saved_modes = if polish { modes.clone() } else { Vec::new() };
    let (mut t0, mut t1, mut t2, mut tn) = (
        [0.0; 3 * MAX_COMPONENTS],
        [0.0; 3 * MAX_COMPONENTS],
        [0.0; 3 * MAX_COMPONENTS],
        [0.0; 3 * MAX_COMPONENTS],
    );
    let (floor, threads) = (opts.var_floor, opts.threads);
    let end = |p, ll, steps, converged, merged| EmRun {
        p,
        ll,
        steps,
        converged,
        merged,
    };
    loop {
        // (The scores at the start of a round, what the polish starts from: for three
        // components 8 scores and 36 products per event, little beside its three
        // quadratures.)
        let sc = polish.then_some(&mut scores);
        let (p1, ll0) = em_step(obs, &p, floor, threads, &mut scratch, &mut modes, sc);
        steps += 1;
        let gain = ll0 - prev_ll;
        if gain.abs() <= opts.tol && !rejected {
            return end(p, ll0, steps, true, false);
        }
        if steps >= opts.max_iter {
            return end(p, ll0, steps, false, false);
        }
        if known.iter().any(|(kp, kll)| ll0 < *kll && near(&p, kp)) {
            return end(p, ll0, steps, false, true);
        }
        if polish && gain.abs() <= POLISH_FROM && !rejected {
            saved_modes.copy_from_slice(&modes);
            let mut ws = Work {
                obs,
                opts,
                scratch: &mut scratch,
                modes: &mut modes,
                steps: &mut steps,
            };
            match newton(&mut ws, p, ll0, &scores) {
                Polish::Converged(q, ll) => return end(q, ll, steps, true, false),
                Polish::OutOfSteps(q, ll) => return end(q, ll, steps, false, false),
                // Not near yet: EM's round goes on below, and may hand over later.
                Polish::NotNear => {}
                // Stalled: EM's round goes on below from where the polish began, with
                // the warm starts it had then, as if it had not been tried (what the
                // Newton steps gained is dropped, so that they cannot lead EM
                // elsewhere), and no polish again.
                Polish::Stalled => {
                    modes.copy_from_slice(&saved_modes);
                    polish = false;
                }
            }
        }
        let (p2, ll1) = em_step(obs, &p1, floor, threads, &mut scratch, &mut modes, None);
        steps += 1;
        p.to_vec(&mut t0);
        p1.to_vec(&mut t1);
        p2.to_vec(&mut t2);
        let (mut rr, mut vv) = (0.0, 0.0);
        for i in 0..3 * k {
            let r = t1[i] - t0[i];
            let v = t2[i] - 2.0 * t1[i] + t0[i];
            rr += r * r;
            vv += v * v;
        }
        let alpha = if vv > 0.0 { -(rr / vv).sqrt() } else { -1.0 };
        let mut next = p2;
        rejected = false;
        if alpha < -1.0 {
            let a = alpha.max(-64.0);
            for i in 0..3 * k {
                let r = t1[i] - t0[i];
                let v = t2[i] - 2.0 * t1[i] + t0[i];
                tn[i] = t0[i] - 2.0 * a * r + a * a * v;
            }
            if let Some(pe) = P::from_vec(k, &tn, floor) {
                // Stabilise with one EM step; keep it only if it did not lose likelihood.
                let (ps, lle) = em_step(obs, &pe, floor, threads, &mut scratch, &mut modes, None);
                steps += 1;
                if lle.is_finite() && lle >= ll1 {
                    next = ps;
                } else {
                    rejected = strict;
                }
            }
        }
        // Convergence is judged on the likelihoods at the start of successive rounds.
        prev_ll = ll0;
        p = next;
    }
}

/// Gain per EM round (mean log-likelihood, nats per event) below which a run to a
/// tighter `tol` goes on with Newton steps (module docs, "Polish"). Measured on six runs of 20 000-event
/// `mixed`, `dopc` and `smchol` scenes: handing over at 1e-4, 1e-5 or 1e-6 all end
/// within 2e-9 of plain EM's optimum at tol 1e-9, in 2–7 Newton steps; from 1e-4 with
/// the fewest E-steps in all (17–28 against plain EM's 25–79).
pub const POLISH_FROM: f64 = 1e-4;

/// Trial points of one Newton step: the full step, then halved up to this many − 1 times.
const LINE_SEARCH: usize = 4;
/// Longest Newton step the polish takes: a mean by this many of its sds, an ln σ or a
/// logit by this much (twice [`NEAR`]). Near the optimum the steps are far shorter; a
/// longer one means EM handed over on a plateau it would have left. Without this bound
/// (and EM going on from where the polish began), on small odd event sets
/// (`small_and_odd_event_sets_fit_finitely`) the polish wandered from such a plateau,
/// in many short steps on a poor information matrix, towards a lower optimum than EM
/// alone reached.
const TRUST: f64 = 0.1;
/// Newton steps of one polish at most (near an optimum it needs 2–7).
const NEWTON_STEPS: usize = 8;

/// What [`newton`] works with: the events, the options, the E-step's buffers and the
/// run's count of E-steps.
struct Work<'a, 'o> {
    obs: &'o [DeformObs],
    opts: &'a DeconvOptions,
    scratch: &'a mut [Sums],
    modes: &'a mut [f64],
    steps: &'a mut usize,
}

/// How a [`newton`] polish ended: at a point (with its mean log-likelihood), or with
/// EM to go on from where it began.
enum Polish {
    /// At the optimum, to `tol`.
    Converged(P, f64),
    /// At `max_iter`.
    OutOfSteps(P, f64),
    /// EM goes on (no step kept, a singular information, a long step,
    /// [`NEWTON_STEPS`] steps, or an EM step that still gains more).
    Stalled,
    /// The first step was long ([`TRUST`]): not near an optimum yet; EM goes on, no
    /// E-step spent, and may hand over again later.
    NotNear,
}

/// The polish: Newton steps on the log-likelihood from `p` (mean log-likelihood `ll`,
/// events' scores `scores` there), in the parameters of
/// [`Scores`], with the summed outer product of the events' scores for the negative
/// Hessian (BHHH: Berndt, Hall, Hall & Hausman 1974). EM creeps along the likelihood's
/// flat directions (a weakly identified outlier component) at a rate that the
/// acceleration only partly cures; the Newton step takes them at once, and near the
/// optimum each step gains one to two orders of magnitude. Each trial point costs one
/// E-step (which also gives its scores); a step is kept when it does not lose
/// likelihood, else halved ([`LINE_SEARCH`]); a step longer than [`TRUST`] is not
/// taken.
///
/// Ends [`Polish::Converged`] when a full step gained at most `tol`, its predicted gain
/// ½·gᵀ·d is below `tol` too, and one EM step from there gains at most `tol` (the
/// better of the two points is returned).
fn newton(w: &mut Work, mut p: P, mut ll: f64, scores: &Scores) -> Polish {
    let (k, n) = (p.k, w.obs.len() as f64);
    let np = 3 * k - 1;
    let (floor, threads, tol) = (w.opts.var_floor, w.opts.threads, w.opts.tol);
    let mut sc = *scores;
    for taken in 0..NEWTON_STEPS {
        if *w.steps >= w.opts.max_iter {
            return Polish::OutOfSteps(p, ll);
        }
        let Some(d) = newton_direction(&sc, np) else {
            return Polish::Stalled;
        };
        // Near an optimum the Newton step is short; a long one says EM handed over on
        // a plateau it would have left (a gain below POLISH_FROM is not proof of an
        // optimum close by), where the information is a poor guide.
        let reach = (0..k)
            .map(|j| (d[j] / p.s[j]).abs().max(d[k + j].abs()))
            .chain(d[2 * k..np].iter().map(|v| v.abs()))
            .fold(0.0, f64::max);
        if !(reach <= TRUST) {
            return if taken == 0 {
                Polish::NotNear
            } else {
                Polish::Stalled
            };
        }
        let predicted = 0.5
            * sc.g[..np]
                .iter()
                .zip(&d[..np])
                .map(|(g, d)| g * d)
                .sum::<f64>()
            / n;
        let mut lam = 1.0;
        let mut kept = None;
        for _ in 0..LINE_SEARCH {
            if let Some(t) = p.newton_moved(&d, lam, floor) {
                let mut sc2 = Scores::ZERO;
                let (t_em, ll2) = em_step(
                    w.obs,
                    &t,
                    floor,
                    threads,
                    w.scratch,
                    w.modes,
                    Some(&mut sc2),
                );
                *w.steps += 1;
                if ll2.is_finite() && ll2 >= ll {
                    kept = Some((t, ll2, sc2, t_em));
                    break;
                }
                if *w.steps >= w.opts.max_iter {
                    return Polish::OutOfSteps(p, ll);
                }
            }
            lam *= 0.5;
        }
        let Some((t, ll2, sc2, t_em)) = kept else {
            return Polish::Stalled;
        };
        let gain = ll2 - ll;
        (p, ll, sc) = (t, ll2, sc2);
        if gain <= tol && predicted <= tol && lam == 1.0 {
            // The check: where the information B overstates the curvature (the
            // scores of a few very precise events under a model that cannot explain
            // them), Newton steps shrink and gain little while EM still gains more.
            // One EM step from here must gain at most `tol` too; if it gains more,
            // the polish has stalled.
            if *w.steps >= w.opts.max_iter {
                return Polish::OutOfSteps(p, ll);
            }
            let (_, ll_e) = em_step(w.obs, &t_em, floor, threads, w.scratch, w.modes, None);
            *w.steps += 1;
            if !(ll_e.is_finite() && ll_e - ll > tol) {
                return if ll_e > ll {
                    Polish::Converged(t_em, ll_e)
                } else {
                    Polish::Converged(p, ll)
                };
            }
            return Polish::Stalled;
        }
    }
    Polish::Stalled
}

/// The Newton direction d = B⁻¹·g for the scores' B (lower triangle) and g, by
/// Cholesky; `None` when B is not positive definite to working precision (a pivot
/// below 1e-12 of the largest diagonal entry: a parameter the events say nothing about,
/// such as the weight of an emptied component).
fn newton_direction(sc: &Scores, np: usize) -> Option<[f64; MAX_PARAMS]> {
    let b = &sc.b;
    let big = (0..np).map(|a| b[a * np + a]).fold(0.0, f64::max);
    if !(big > 0.0 && big.is_finite()) {
        return None;
    }
    let mut l = [0.0; MAX_PARAMS * MAX_PARAMS];
    for i in 0..np {
        for j in 0..=i {
            let mut sum = b[i * np + j];
            for m in 0..j {
                sum -= l[i * np + m] * l[j * np + m];
            }
            if i == j {
                if !(sum > 1e-12 * big) {
                    return None;
                }
                l[i * np + i] = sum.sqrt();
            } else {
                l[i * np + j] = sum / l[j * np + j];
            }
        }
    }
    let mut y = [0.0; MAX_PARAMS];
    for i in 0..np {
        let mut s = sc.g[i];
        for m in 0..i {
            s -= l[i * np + m] * y[m];
        }
        y[i] = s / l[i * np + i];
    }
    let mut x = [0.0; MAX_PARAMS];
    for i in (0..np).rev() {
        let mut s = y[i];
        for m in i + 1..np {
            s -= l[m * np + i] * x[m];
        }
        x[i] = s / l[i * np + i];
    }
    x[..np].iter().all(|v| v.is_finite()).then_some(x)
}

/// How close (components matched by rank of mean) a run must come to a known optimum
/// to count as on its way there: every weight and sd within 5 % (in ln), every mean
/// within 0.05 sd. Distinct local optima of a mixture are different decompositions,
/// far apart on this scale; the screening tolerance leaves a run of the same optimum
/// about 0.02 away along the likelihood's flat directions.
const NEAR: f64 = 0.05;

/// [`NEAR`]: whether `a` and `b` are the same decomposition to within it.
fn near(a: &P, b: &P) -> bool {
    let k = a.k;
    if b.k != k {
        return false;
    }
    let (ia, ib) = (by_mean(a), by_mean(b));
    (0..k).all(|r| {
        let (x, y) = (ia[r], ib[r]);
        let sd = a.s[x].min(b.s[y]);
        (a.m[x] - b.m[y]).abs() <= NEAR * sd
            && (a.s[x] / b.s[y]).ln().abs() <= NEAR
            && (a.w[x] / b.w[y]).ln().abs() <= NEAR
    })
}

/// The labels of `p` in order of increasing mean.
fn by_mean(p: &P) -> [usize; MAX_COMPONENTS] {
    let mut idx = [0, 1, 2, 3, 4, 5, 6, 7];
    idx[..p.k].sort_by(|&x, &y| p.m[x].total_cmp(&p.m[y]));
    idx
}

fn finish(obs: &[DeformObs], p: P, ll: f64, steps: usize, conv: bool, sorted: bool) -> DeconvFit {
    let k = p.k;
    let (w, m, s) = (p.w[..k].to_vec(), p.m[..k].to_vec(), p.s[..k].to_vec());
    let model = if sorted {
        Gmm::new(w, m, s)
    } else {
        Gmm::new_labelled(w, m, s)
    }
    .expect("EM keeps weights > 0, sds > 0, means finite");
    let n = obs.len();
    DeconvFit {
        model,
        log_likelihood: ll,
        bic: super::bic_from(ll, n, k),
        n_iter: steps,
        converged: conv,
        n_events: n,
    }
}

fn check(obs: &[DeformObs], opts: &DeconvOptions) -> Result<(), MixtureError> {
    if obs.is_empty() {
        return Err(MixtureError::Empty);
    }
    if let Some((index, o)) = obs.iter().enumerate().find(|(_, o)| {
        !(o.d.is_finite()
            && o.b.is_finite()
            && o.b > 0.0
            && o.c.is_finite()
            && o.sd_d.is_finite()
            && o.sd_d > 0.0)
    }) {
        return Err(MixtureError::NonFinite { index, value: o.d });
    }
    if !(opts.tol.is_finite() && opts.tol >= 0.0) {
        return Err(MixtureError::InvalidOption {
            name: "tol",
            value: opts.tol,
            why: "must be finite and ≥ 0",
        });
    }
    if opts.max_iter < 1 {
        return Err(MixtureError::InvalidOption {
            name: "max_iter",
            value: 0.0,
            why: "must be at least 1",
        });
    }
    if !(opts.var_floor.is_finite() && opts.var_floor > 0.0) {
        return Err(MixtureError::InvalidOption {
            name: "var_floor",
            value: opts.var_floor,
            why: "must be finite and > 0",
        });
    }
    Ok(())
}

/// EM from `start` only, to the local optimum; the result keeps the start's label
/// order. The live sorter uses it for "the optimum nearest the current model".
///
/// # Errors
/// [`MixtureError::Empty`], [`MixtureError::NonFinite`] (index of the first bad
/// observation), or an invalid option.
pub fn refine(
    obs: &[DeformObs],
    start: &Gmm,
    opts: &DeconvOptions,
) -> Result<DeconvFit, MixtureError> {
    check(obs, opts)?;
    let r = run_em(obs, P::from_gmm(start, opts.var_floor), opts, true, &[]);
    Ok(finish(obs, r.p, r.ll, r.steps, r.converged, false))
}

/// The deconvolved fit from several starting models (the highest likelihood wins,
/// the earliest on ties; screened as the module docs say), components sorted by mean.
/// Every start must have the same number of components. `n_iter` counts the EM steps
/// of the subsample's screening too (each ~n/2048 times cheaper than one on all
/// events).
///
/// # Errors
/// As [`refine`], and [`MixtureError::NoComponents`] when `starts` is empty.
pub fn fit_from_starts(
    obs: &[DeformObs],
    starts: &[Gmm],
    opts: &DeconvOptions,
) -> Result<DeconvFit, MixtureError> {
    check(obs, opts)?;
    // Screening: every start to a loose tolerance, then only the best on to `tol`.
    // Starts that head for different optima differ by ≥ 1e-3 nats per event long
    // before the loose tolerance is reached; starts that head for the same one would
    // each pay the whole way to `tol` for one answer.
    let screen = DeconvOptions {
        tol: opts.tol.max(SCREEN_TOL),
        ..*opts
    };
    let mut candidates: Vec<P> = starts
        .iter()
        .map(|s| P::from_gmm(s, opts.var_floor))
        .collect();
    let mut steps = 0;
    // Many events: the starts screened on a subsample first; those that lead to
    // distinct optima there (best first) are the full data's starts — usually one.
    // (From its own start, not from the subsample's optimum: that one's outlier
    // component, fitted to a few dozen events, is further along the likelihood's flat
    // direction from the full data's answer than the start is.)
    if obs.len() >= SUBSAMPLE_FROM && candidates.len() > 1 {
        let sub: Vec<DeformObs> = obs.iter().step_by(obs.len() / SUBSAMPLE).copied().collect();
        let mut found = screen_starts(&sub, &candidates, &screen, &mut steps);
        found.sort_by(|a, b| b.1.ll.total_cmp(&a.1.ll));
        candidates = found.iter().map(|(i, _)| candidates[*i]).collect();
    }
    let b = if candidates.len() == 1 {
        // One start: straight to `tol`.
        let r = run_em(obs, candidates[0], opts, true, &[]);
        steps += r.steps;
        r
    } else {
        let found = screen_starts(obs, &candidates, &screen, &mut steps);
        // The highest likelihood, the earliest on ties.
        found
            .into_iter()
            .map(|(_, r)| r)
            .reduce(|b, r| if r.ll > b.ll { r } else { b })
            .ok_or(MixtureError::NoComponents(0))?
    };

    let (p, ll, conv) = if screen.tol > opts.tol && b.converged && candidates.len() > 1 {
        let r = run_em(obs, b.p, opts, true, &[]);
        steps += r.steps;
        (r.p, r.ll, r.converged)
    } else {
        (b.p, b.ll, b.converged)
    };
    Ok(finish(obs, p, ll, steps, conv, true))
}

/// Every start in `starts` from its point to `screen`'s tolerance, except that a start
/// that comes [`near`] an optimum an earlier one reached (at a lower likelihood) stops
/// there: it would reach the same answer. Returns the runs that were not merged with
/// their start's index, in start order (the first always is); adds the steps taken
/// to `steps`.
fn screen_starts(
    obs: &[DeformObs],
    starts: &[P],
    screen: &DeconvOptions,
    steps: &mut usize,
) -> Vec<(usize, EmRun)> {
    let mut known: Vec<(P, f64)> = Vec::with_capacity(starts.len());
    let mut found = Vec::with_capacity(starts.len());
    for (i, &s) in starts.iter().enumerate() {
        let r = run_em(obs, s, screen, false, &known);
        *steps += r.steps;
        if !r.merged {
            known.push((r.p, r.ll));
            found.push((i, r));
        }
    }
    found
}

/// Tolerance (change of the mean log-likelihood per event, nats) to which every start
/// of [`fit_from_starts`] runs before the best one alone goes on.
const SCREEN_TOL: f64 = 1e-6;

/// Events from which [`fit_from_starts`] screens its starts on a subsample first …
const SUBSAMPLE_FROM: usize = 8 * 1024;
/// … of about this many events (every ⌊n/2048⌋-th).
const SUBSAMPLE: usize = 2048;

/// Starting models for k components: `plain` (the plain mixture's fit of the measured
/// ln K, if any, with its sds shrunk by the median measurement error so that the
/// deconvolution starts near its answer) and an equal-count split of the events
/// ordered by decreasing d (increasing K).
pub fn default_starts(obs: &[DeformObs], k: usize, plain: Option<&Gmm>) -> Vec<Gmm> {
    let mut starts = Vec::new();
    if let Some(g) = plain.filter(|g| g.n_components() == k) {
        starts.push(g.clone());
    }
    let n = obs.len();
    let k = k.clamp(1, MAX_COMPONENTS).min(n.max(1));
    // ln K at the measured D (at D's error where D ≤ error: a stiff guess).
    let mut x: Vec<f64> = obs
        .iter()
        .map(|o| o.c - o.b * o.d.max(o.sd_d).ln())
        .collect();
    x.sort_by(f64::total_cmp);
    let (mut w, mut m, mut s) = (Vec::new(), Vec::new(), Vec::new());
    for j in 0..k {
        let block = &x[j * n / k..((j + 1) * n / k).max(j * n / k + 1).min(n)];
        let mean = block.iter().sum::<f64>() / block.len() as f64;
        let var = block.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / block.len() as f64;
        w.push(block.len().max(1) as f64);
        m.push(mean);
        s.push(var.sqrt().max(0.05));
    }
    if let Ok(g) = Gmm::new(w, m, s) {
        starts.push(g);
    }
    starts
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    fn obs_for(rng: &mut Rng, law: &DirectLaw, u: f64, area: f64, s: f64) -> DeformObs {
        let ln_scale = crate::physics::laws::ln_scale(4.713, 0.08, 20.0);
        let d_true = law.deform_for(u.exp(), area, 20.0, ln_scale);
        DeformObs::new(law, d_true + s * rng.normal(), area, 20.0, ln_scale, s).unwrap()
    }

    /// `n` events from seed `seed`: event i has true ln K `means[i % len] + spread·z`,
    /// an area uniform in `areas` (µm²) and the error sd `err(rng)` of D.
    fn cycled_obs(
        seed: u64,
        n: usize,
        means: &[f64],
        spread: f64,
        areas: (f64, f64),
        err: impl Fn(&mut Rng) -> f64,
    ) -> Vec<DeformObs> {
        let law = DirectLaw::default();
        let mut rng = Rng::new(seed);
        (0..n)
            .map(|i| {
                let u = means[i % means.len()] + spread * rng.normal();
                let area = rng.range(areas.0, areas.1);
                let s = err(&mut rng);
                obs_for(&mut rng, &law, u, area, s)
            })
            .collect()
    }

    /// Brute-force trapezoid integration of Iᵢⱼ over a fine grid of u.
    fn brute(o: &DeformObs, mu: f64, sd: f64) -> (f64, f64, f64) {
        let (lo, hi, n) = (mu - 12.0 * sd, mu + 12.0 * sd, 200_000);
        let h = (hi - lo) / n as f64;
        let (mut s0, mut s1, mut s2) = (0.0, 0.0, 0.0);
        for i in 0..=n {
            let u = lo + i as f64 * h;
            let dt = ((o.c - u) / o.b).exp();
            let f = (-0.5 * ((u - mu) / sd).powi(2)).exp()
                / (sd * (2.0 * std::f64::consts::PI).sqrt())
                * (-0.5 * ((o.d - dt) / o.sd_d).powi(2)).exp()
                / (o.sd_d * (2.0 * std::f64::consts::PI).sqrt());
            let wt = if i == 0 || i == n { 0.5 } else { 1.0 };
            s0 += wt * f * h;
            s1 += wt * f * h * u;
            s2 += wt * f * h * u * u;
        }
        let m = s1 / s0;
        (s0.ln(), m, s2 / s0 - m * m)
    }

    #[test]
    fn gauss_legendre_tables() {
        for q in 0..4 {
            assert!((GL_LNW[q] - GL_W[q].ln()).abs() < 1e-15, "node {q}");
        }
    }

    #[test]
    fn gauss_hermite_tables() {
        for k in 0..10 {
            assert!(
                (GH_LNW[k] - (GH_W[k].ln() + GH_T[k] * GH_T[k])).abs() < 1e-14,
                "node {k}"
            );
            assert_eq!(GH_T[k], -GH_T[9 - k]);
        }
        // Exact for polynomials up to degree 19 against e^{−t²}: ∫ t⁴ e^{−t²} = 3√π/4.
        let m4: f64 = (0..10).map(|k| GH_W[k] * GH_T[k].powi(4)).sum();
        assert!((m4 - 0.75 * std::f64::consts::PI.sqrt()).abs() < 1e-13);
        let m0: f64 = GH_W.iter().sum();
        assert!((m0 - std::f64::consts::PI.sqrt()).abs() < 1e-13);
    }

    #[test]
    fn quadrature_matches_brute_force() {
        let law = DirectLaw::default();
        let mut rng = Rng::new(3);
        let mut worst: f64 = 0.0;
        // Soft, stiff, very stiff events against soft, stiff and outlier components,
        // and D ≤ 0 observations.
        for &(u, area) in &[
            (-1.68, 60.0),
            (-1.68, 220.0),
            (0.92, 100.0),
            (0.92, 200.0),
            (2.5, 150.0),
            (-2.9, 80.0),
        ] {
            for _ in 0..4 {
                let o = obs_for(&mut rng, &law, u, area, 1.1e-3);
                let comps = [
                    (-1.68, 0.3),
                    (0.92, 0.3),
                    (-2.9, 0.55),
                    (0.5, 1.2),
                    (0.9, 0.02),
                ];
                let exact: Vec<(f64, f64, f64)> =
                    comps.iter().map(|&(mu, sd)| brute(&o, mu, sd)).collect();
                let top = exact.iter().map(|e| e.0).fold(f64::NEG_INFINITY, f64::max);
                for (&(mu, sd), &(ll, m, v)) in comps.iter().zip(&exact) {
                    // Only where the component has any say: within 30 nats of the best.
                    if ll < top - 30.0 {
                        continue;
                    }
                    let t = component_term(&o, mu, sd);
                    let err = (t.log_like - ll).abs();
                    worst = worst.max(err);
                    assert!(
                        err < 1e-4,
                        "d {} area {area} μ {mu} σ {sd}: ln I {} vs {ll}",
                        o.d,
                        t.log_like
                    );
                    assert!(
                        (t.mean_u - m).abs() < 1e-3 * (1.0 + v.sqrt()),
                        "E[u] {} vs {m}",
                        t.mean_u
                    );
                    assert!(
                        (t.var_u - v).abs() < 2e-2 * v + 1e-6,
                        "Var[u] {} vs {v}",
                        t.var_u
                    );
                }
            }
        }
        eprintln!("worst |Δ ln I| = {worst:.2e}");
        assert!(worst > 0.0, "the comparison ran");
    }

    /// Without measurement error worth the name, the deconvolved fit is the plain
    /// mixture of the measured ln K (the integrand is a delta at u = x).
    #[test]
    fn tiny_errors_give_the_plain_mixture() {
        let law = DirectLaw::default();
        let mut rng = Rng::new(11);
        let mut obs = Vec::new();
        for i in 0..3000 {
            let u = if i % 2 == 0 {
                -1.7 + 0.3 * rng.normal()
            } else {
                -0.9 + 0.25 * rng.normal()
            };
            let area = rng.range(60.0, 225.0);
            obs.push(obs_for(&mut rng, &law, u, area, 1e-7));
        }
        let x: Vec<f64> = obs.iter().map(|o| o.ln_k_measured().unwrap()).collect();
        let plain = crate::mixture::fit(
            &x,
            &crate::mixture::FitOptions {
                components: crate::mixture::Components::Fixed(2),
                n_init: 3,
                max_iter: 5000,
                ..Default::default()
            },
        )
        .unwrap();
        let dc = fit_from_starts(
            &obs,
            std::slice::from_ref(&plain.model),
            &DeconvOptions::default(),
        )
        .unwrap();
        for j in 0..2 {
            assert!(
                (dc.model.means()[j] - plain.model.means()[j]).abs() < 1e-4,
                "mean {j}: {:?} vs {:?}",
                dc.model,
                plain.model
            );
            assert!(
                (dc.model.sds()[j] / plain.model.sds()[j] - 1.0).abs() < 1e-3,
                "sd {j}"
            );
            assert!(
                (dc.model.weights()[j] - plain.model.weights()[j]).abs() < 1e-4,
                "weight {j}"
            );
        }
    }

    /// A known mixture of true ln K, measured through the camera's error: the fit
    /// recovers the truth within its statistical error, where the plain mixture of the
    /// measured ln K inflates the stiff population's sd.
    #[test]
    fn recovers_a_known_mixture_through_the_measurement_error() {
        let law = DirectLaw::default();
        let mut rng = Rng::new(5);
        let truth = [(0.5, -1.68, 0.30), (0.5, 0.916, 0.25)];
        let mut obs = Vec::new();
        for _ in 0..6000 {
            let (_, mu, sd) = if rng.uniform() < 0.5 {
                truth[0]
            } else {
                truth[1]
            };
            let (u, area) = (mu + sd * rng.normal(), rng.range(60.0, 225.0));
            obs.push(obs_for(&mut rng, &law, u, area, 1.1e-3));
        }
        let x: Vec<f64> = obs.iter().filter_map(DeformObs::ln_k_measured).collect();
        let plain = crate::mixture::fit(
            &x,
            &crate::mixture::FitOptions {
                components: crate::mixture::Components::Fixed(2),
                n_init: 3,
                max_iter: 3000,
                ..Default::default()
            },
        )
        .unwrap();
        let starts = default_starts(&obs, 2, Some(&plain.model));
        let r = fit_from_starts(&obs, &starts, &DeconvOptions::default()).unwrap();
        eprintln!(
            "plain {:?}\ndeconvolved {:?} ({} steps)",
            plain.model, r.model, r.n_iter
        );
        assert!(r.converged);
        for (j, &(w, mu, sd)) in truth.iter().enumerate() {
            // Standard errors at n ≈ 3000 per class: mean ≈ sd/√n·(1 + error) < 0.01,
            // sd ≈ 0.02 relative; bounds at about 4 of them.
            assert!(
                (r.model.means()[j] - mu).abs() < 0.04,
                "mean {j}: {} vs {mu}",
                r.model.means()[j]
            );
            assert!(
                (r.model.sds()[j] / sd - 1.0).abs() < 0.10,
                "sd {j}: {} vs {sd}",
                r.model.sds()[j]
            );
            assert!((r.model.weights()[j] - w).abs() < 0.03, "weight {j}");
        }
        assert!(
            plain.model.sds()[1] > 2.0 * truth[1].2,
            "the plain mixture inflates the stiff sd: {}",
            plain.model.sds()[1]
        );
        // refine from the answer stays there and keeps the labels.
        let again = refine(&obs, &r.model, &DeconvOptions::default()).unwrap();
        assert!((again.log_likelihood - r.log_likelihood).abs() < 1e-7);
        assert!((again.model.means()[1] - r.model.means()[1]).abs() < 1e-3);
    }

    /// The scores are the gradient of the log-likelihood: against central differences
    /// of the E-step's log-likelihood in each of the polish's parameters (μⱼ, ln σⱼ,
    /// ln(wⱼ/w₀)), at a point away from the optimum; their outer products give a
    /// positive definite matrix (a Newton direction exists).
    #[test]
    fn scores_are_the_gradient_of_the_log_likelihood() {
        let obs = cycled_obs(
            3,
            1500,
            &[0.9, -1.7, -1.7, -3.0],
            0.35,
            (60.0, 225.0),
            |_| 1.1e-3,
        );
        let g = Gmm::new(
            vec![0.15, 0.5, 0.35],
            vec![-2.8, -1.6, 0.8],
            vec![0.6, 0.3, 0.35],
        )
        .unwrap();
        let p = P::from_gmm(&g, 1e-4);
        let (k, np, n) = (3, 8, obs.len() as f64);
        let total_ll = |q: &P| {
            let mut scratch = vec![Sums::ZERO; obs.len().div_ceil(E_BLOCK)];
            let mut modes = vec![f64::NAN; obs.len() * k];
            em_step(&obs, q, 1e-4, 1, &mut scratch, &mut modes, None).1 * n
        };
        let mut sc = Scores::ZERO;
        let mut scratch = vec![Sums::ZERO; obs.len().div_ceil(E_BLOCK)];
        let mut modes = vec![f64::NAN; obs.len() * k];
        em_step(&obs, &p, 1e-4, 1, &mut scratch, &mut modes, Some(&mut sc));
        let h = 1e-5;
        for a in 0..np {
            let mut d = [0.0; MAX_PARAMS];
            d[a] = 1.0;
            let up = p.newton_moved(&d, h, 1e-4).unwrap();
            let down = p.newton_moved(&d, -h, 1e-4).unwrap();
            let numeric = (total_ll(&up) - total_ll(&down)) / (2.0 * h);
            // The logits' scores are qⱼ − wⱼ, exact; those of μ and ln σ are built from
            // the rule's posterior moments, which are as accurate as the rule (the
            // variance's to a few 1e-4 of it here), not from the derivative of its
            // integral. EM's fixed point is the zero of the same moments.
            let rel = if a >= 2 * k { 1e-7 } else { 1e-3 };
            assert!(
                (sc.g[a] - numeric).abs() <= rel * numeric.abs().max(1.0),
                "parameter {a}: score {} vs central difference {numeric}",
                sc.g[a]
            );
            assert!(sc.b[a * np + a] > 0.0);
        }
        assert!(newton_direction(&sc, np).is_some());
    }

    /// The polish ends at EM's optimum: on three populations with a weak outlier
    /// component (the flat direction EM creeps along), the polished fit's likelihood is
    /// that of EM run to a thousand times tighter a tolerance without it, to 1e-9, its
    /// parameters within 1e-3 (means in sds, sds and weights relative), in fewer
    /// E-steps than EM to the default tolerance; and a refine from a point off the
    /// optimum lands there too.
    #[test]
    fn polish_reaches_the_em_optimum() {
        // 5 % outliers, the rest soft and stiff in equal parts.
        let means: Vec<f64> = (0..20)
            .map(|i| match i {
                0 => -3.0,
                i if i % 2 == 0 => 0.9,
                _ => -1.7,
            })
            .collect();
        let obs = cycled_obs(8, 4000, &means, 0.3, (60.0, 225.0), |_| 1.1e-3);
        let starts = default_starts(&obs, 3, None);
        let em = |tol| DeconvOptions {
            tol,
            polish: false,
            ..DeconvOptions::default()
        };
        let reference = fit_from_starts(&obs, &starts, &em(1e-12)).unwrap();
        let plain_em = fit_from_starts(&obs, &starts, &em(1e-9)).unwrap();
        let polished = fit_from_starts(&obs, &starts, &DeconvOptions::default()).unwrap();
        assert!(reference.converged && polished.converged);
        assert!(
            (polished.log_likelihood - reference.log_likelihood).abs() < 1e-9,
            "{} vs {}",
            polished.log_likelihood,
            reference.log_likelihood
        );
        let close = |f: &DeconvFit| {
            (0..3).all(|j| {
                let (a, b) = (&f.model, &reference.model);
                (a.means()[j] - b.means()[j]).abs() / b.sds()[j] < 1e-3
                    && (a.sds()[j] / b.sds()[j] - 1.0).abs() < 1e-3
                    && (a.weights()[j] / b.weights()[j] - 1.0).abs() < 1e-3
            })
        };
        assert!(
            close(&polished),
            "{:?} vs {:?}",
            polished.model,
            reference.model
        );
        assert!(
            polished.n_iter < plain_em.n_iter,
            "{} E-steps polished, {} without",
            polished.n_iter,
            plain_em.n_iter
        );
        let off = Gmm::new(
            reference.model.weights().to_vec(),
            reference.model.means().iter().map(|m| m + 0.05).collect(),
            reference.model.sds().iter().map(|s| s * 1.1).collect(),
        )
        .unwrap();
        let r = refine(&obs, &off, &DeconvOptions::default()).unwrap();
        assert!(r.converged);
        assert!((r.log_likelihood - reference.log_likelihood).abs() < 1e-9);
        assert!(close(&r));
    }

    /// The E-step's posteriors (the integrals' logarithms deferred to one per event)
    /// are those of the terms' log-densities combined in log space.
    #[test]
    fn posteriors_match_the_terms() {
        let law = DirectLaw::default();
        let mut rng = Rng::new(21);
        let (w, mu, sd) = ([0.05, 0.5, 0.45], [-2.8, -1.7, 0.9], [0.5, 0.3, 1.2]);
        for i in 0..400 {
            let u = mu[i % 3] + sd[i % 3] * rng.normal();
            let area = rng.range(60.0, 225.0);
            let o = obs_for(&mut rng, &law, u, area, 1.1e-3);
            let (mut q, mut eu, mut vu) = ([0.0; 3], [0.0; 3], [0.0; 3]);
            let (arg, lp) = posteriors(&o, &w, &mu, &sd, &mut q, &mut eu, &mut vu);
            let t: Vec<Term> = (0..3).map(|j| component_term(&o, mu[j], sd[j])).collect();
            let a: Vec<f64> = (0..3).map(|j| w[j].ln() + t[j].log_like).collect();
            let mx = a.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let sum: f64 = a.iter().map(|x| (x - mx).exp()).sum();
            assert!(
                (lp - (mx + sum.ln())).abs() < 1e-12 * (1.0 + lp.abs()),
                "{o:?}"
            );
            for j in 0..3 {
                assert!((q[j] - (a[j] - mx).exp() / sum).abs() < 1e-12, "{o:?} q{j}");
                assert_eq!((eu[j], vu[j]), (t[j].mean_u, t[j].var_u));
            }
            assert!(q[arg] >= q.iter().copied().fold(0.0, f64::max));
        }
    }

    /// A term whose Newton search starts at the mode of a nearby component (the
    /// previous EM step's) is the term started cold, to well within the quadrature's
    /// own error (up to 7e-5 against brute force, `quadrature_matches_brute_force`):
    /// the rule is centred within 1e-3 posterior sds of the mode either way, and only
    /// where the integrand is far from Gaussian (a stiff event under a broad
    /// component) does that show, at a few 1e-7.
    #[test]
    fn warm_started_terms_are_the_cold_ones() {
        let law = DirectLaw::default();
        let mut rng = Rng::new(8);
        let mut worst: f64 = 0.0;
        for i in 0..2000 {
            let (mu, sd) = [(-1.7, 0.3), (0.9, 0.3), (-2.8, 0.5), (0.5, 1.2)][i % 4];
            let u = mu + sd * rng.normal();
            let area = rng.range(60.0, 225.0);
            let o = obs_for(&mut rng, &law, u, area, 1.1e-3);
            let cold = component_term(&o, mu, sd);
            // The mode under a component moved by up to 0.1 in mean and 10 % in sd.
            let mut mode = f64::NAN;
            let (dm, ds) = (rng.range(-0.1, 0.1), rng.range(0.9, 1.1));
            raw_term(&o, mu + dm, sd * ds, &mut mode);
            let warm = raw_term(&o, mu, sd, &mut mode).term(&o);
            let err = (warm.log_like - cold.log_like).abs();
            worst = worst.max(err);
            assert!(err < 2e-6, "{o:?} {mu} {sd}: {warm:?} vs {cold:?}");
            assert!((warm.mean_u - cold.mean_u).abs() < 1e-5 * (1.0 + cold.var_u.sqrt()));
            assert!((warm.var_u - cold.var_u).abs() < 1e-4 * cold.var_u + 1e-9);
        }
        eprintln!("worst |Δ ln I| warm vs cold = {worst:.2e}");
    }

    /// The fit of many events (starts screened on a subsample, runs merged when they
    /// come near an optimum already found) reaches the optimum that running every
    /// start on all events to convergence and keeping the best reaches.
    #[test]
    fn screening_shortcuts_reach_the_same_optimum() {
        let law = DirectLaw::default();
        for seed in [1, 2] {
            let mut rng = Rng::new(seed);
            let obs: Vec<DeformObs> = (0..SUBSAMPLE_FROM + 500)
                .map(|i| {
                    let (mu, sd) = match i % 20 {
                        0 => (-2.9, 0.5),
                        1..=10 => (-1.7, 0.3),
                        _ => (0.9, 0.3),
                    };
                    let (u, area) = (mu + sd * rng.normal(), rng.range(60.0, 225.0));
                    obs_for(&mut rng, &law, u, area, 1.1e-3)
                })
                .collect();
            let x: Vec<f64> = obs.iter().filter_map(DeformObs::ln_k_measured).collect();
            let plain = crate::mixture::fit(
                &x,
                &crate::mixture::FitOptions {
                    components: crate::mixture::Components::Fixed(3),
                    ..Default::default()
                },
            )
            .unwrap();
            let starts = default_starts(&obs, 3, Some(&plain.model));
            assert_eq!(starts.len(), 2);
            let opts = DeconvOptions::default();
            let fast = fit_from_starts(&obs, &starts, &opts).unwrap();
            let full = starts
                .iter()
                .map(|s| refine(&obs, s, &opts).unwrap())
                .reduce(|b, r| {
                    if r.log_likelihood > b.log_likelihood {
                        r
                    } else {
                        b
                    }
                })
                .unwrap();
            assert!(fast.converged);
            assert!(
                (fast.log_likelihood - full.log_likelihood).abs() < 1e-7,
                "seed {seed}: {} vs {}",
                fast.log_likelihood,
                full.log_likelihood
            );
            let mut sorted = full.model.clone();
            sorted = Gmm::new(
                sorted.weights().to_vec(),
                sorted.means().to_vec(),
                sorted.sds().to_vec(),
            )
            .unwrap();
            for j in 0..3 {
                assert!(
                    (fast.model.means()[j] - sorted.means()[j]).abs() < 2e-3,
                    "{j}"
                );
                assert!(
                    (fast.model.sds()[j] / sorted.sds()[j] - 1.0).abs() < 5e-3,
                    "{j}"
                );
                assert!(
                    (fast.model.weights()[j] - sorted.weights()[j]).abs() < 1e-3,
                    "{j}"
                );
            }
        }
    }

    /// `near` matches components by the rank of their means, and a change of 10 % in
    /// one weight is not near.
    #[test]
    fn near_is_label_free_and_tight() {
        let g = Gmm::new(
            vec![0.1, 0.5, 0.4],
            vec![-2.8, -1.7, 0.9],
            vec![0.5, 0.3, 0.3],
        )
        .unwrap();
        let a = P::from_gmm(&g, 1e-4);
        let mut b = a;
        b.w.swap(0, 2);
        b.m.swap(0, 2);
        b.s.swap(0, 2);
        assert!(near(&a, &b) && near(&b, &a));
        let mut c = a;
        c.m[1] += 0.01;
        c.s[2] *= 1.03;
        assert!(near(&a, &c));
        c.w[0] *= 1.1;
        assert!(!near(&a, &c));
        let mut d = a;
        d.m[2] += 0.05 * 0.3 * 1.01;
        assert!(!near(&a, &d));
    }

    /// The E-step on several threads gives the fit of one, bit for bit: the sums are
    /// over fixed blocks added in block order (6000 events: 24 blocks, one short at the
    /// end; runs of different lengths on 3 threads, more threads than blocks at 64).
    #[test]
    fn threads_do_not_change_the_fit() {
        let obs = cycled_obs(11, 6000, &[0.9, -1.7, -1.7], 0.3, (60.0, 225.0), |_| 1.1e-3);
        assert!(obs.len() > 5 * E_BLOCK && !obs.len().is_multiple_of(E_BLOCK));
        let starts = default_starts(&obs, 2, None);
        let fit = |threads| {
            fit_from_starts(
                &obs,
                &starts,
                &DeconvOptions {
                    threads,
                    ..DeconvOptions::default()
                },
            )
            .unwrap()
        };
        let one = fit(1);
        assert!(one.converged);
        for t in [2, 3, 4, 64] {
            let r = fit(t);
            assert_eq!(
                r.log_likelihood.to_bits(),
                one.log_likelihood.to_bits(),
                "{t}"
            );
            assert_eq!(r.model, one.model, "{t} threads");
            assert_eq!(r.n_iter, one.n_iter);
        }
    }

    /// A broad outlier component and two vesicle classes, for the E-step's tests.
    struct Three {
        w: [f64; 3],
        ln_w: [f64; 3],
        mu: [f64; 3],
        sd: [f64; 3],
    }

    impl Three {
        fn comps(&self) -> Comps<'_> {
            Comps {
                w: &self.w,
                ln_w: &self.ln_w,
                mu: &self.mu,
                sd: &self.sd,
            }
        }
    }

    const THREE: Three = Three {
        w: [0.2, 0.5, 0.3],
        // ln 0.2, ln 0.5, ln 0.3 (checked below).
        ln_w: [
            -1.6094379124341003,
            -std::f64::consts::LN_2,
            -1.2039728043259361,
        ],
        mu: [-3.0, -1.7, 0.9],
        sd: [1.2, 0.3, 0.25],
    };

    /// The bits of three components' sums, the log-likelihood and the scores (zero
    /// where not asked for), to compare exactly.
    fn sums_bits(s: &Sums) -> Vec<u64> {
        let mut v = vec![s.ll.to_bits()];
        for j in 0..3 {
            v.extend([s.n[j].to_bits(), s.s1[j].to_bits(), s.s2[j].to_bits()]);
        }
        v.extend(s.scores.g[..8].iter().map(|x| x.to_bits()));
        v.extend(s.scores.b[..64].iter().map(|x| x.to_bits()));
        v
    }

    #[test]
    fn three_components_fixture() {
        for j in 0..3 {
            assert_eq!(THREE.ln_w[j], THREE.w[j].ln());
        }
    }

    /// Four lanes of the adaptive rule are four scalar calls bit for bit (terms and
    /// modes), cold and warm-started, lanes whose Newton searches stop at different
    /// steps side by side; and the block sums built from lanes are those of the scalar
    /// posteriors event by event.
    #[test]
    fn lanes_are_the_scalar_terms() {
        let means = [0.9, -1.7, -3.0, 2.5, -0.5];
        let obs = cycled_obs(23, 2001, &means, 0.5, (30.0, 250.0), |r| {
            r.range(3e-4, 3e-3)
        });
        let bits = |r: &Raw| {
            [
                r.lmax.to_bits(),
                r.lin.to_bits(),
                r.mean_v.to_bits(),
                r.var_v.to_bits(),
            ]
        };
        let mut checked = 0;
        for (mu, sd) in [(-3.0, 1.2), (-1.7, 0.3), (0.9, 0.25), (2.0, 0.02)] {
            for g in obs.chunks_exact(LANES) {
                let o: [&DeformObs; LANES] = std::array::from_fn(|l| &g[l]);
                let m = std::array::from_fn(|l| prior_v(o[l], mu, sd).0);
                let tau = std::array::from_fn(|l| prior_v(o[l], mu, sd).1);
                // Cold, then warm from the cold modes, then warm from shifted ones.
                let mut lane_modes = [f64::NAN; LANES];
                let mut scalar_modes = [f64::NAN; LANES];
                for round in 0..3 {
                    if round == 2 {
                        for (l, md) in lane_modes.iter_mut().enumerate() {
                            *md += 0.3 * (l as f64 - 1.5);
                        }
                        scalar_modes = lane_modes;
                    }
                    let r = adaptive_lanes(o, m, tau, &mut lane_modes);
                    for l in 0..LANES {
                        let t = adaptive(o[l], m[l], tau[l], &mut scalar_modes[l]);
                        assert_eq!(bits(&r[l]), bits(&t), "mu {mu} sd {sd} {:?}", o[l]);
                        assert_eq!(lane_modes[l].to_bits(), scalar_modes[l].to_bits());
                        checked += 1;
                    }
                }
            }
        }
        assert!(checked > 20_000);
        // Block sums (banded terms and a short last group of lanes included).
        let c = THREE.comps();
        let mut modes = vec![f64::NAN; obs.len() * 3];
        let mut ref_modes = modes.clone();
        for _ in 0..2 {
            let got = block_sums_generic(&obs, &c, &mut modes, false);
            let mut want = Sums::ZERO;
            let (mut q, mut eu, mut vu) = ([0.0; 3], [0.0; 3], [0.0; 3]);
            for (o, md) in obs.iter().zip(ref_modes.chunks_mut(3)) {
                // The scalar reference: `raw_term` per component.
                let mut raws = [Raw::ZERO; 3];
                for j in 0..3 {
                    raws[j] = raw_term(o, THREE.mu[j], THREE.sd[j], &mut md[j]);
                }
                let (_, lp) = combine(o, &c, &raws, &mut q, &mut eu, &mut vu);
                want.add_event(lp, &q, &eu, &vu);
            }
            assert_eq!(sums_bits(&got), sums_bits(&want));
            assert!(modes
                .iter()
                .zip(&ref_modes)
                .all(|(a, b)| a.to_bits() == b.to_bits()));
        }
    }

    /// One event's posteriors (components four at a time in lanes, banded ones between
    /// them) are those of the scalar terms bit for bit, for 1 to 8 components.
    #[test]
    fn posteriors_lanes_are_the_scalar_ones() {
        let law = DirectLaw::default();
        let mut rng = Rng::new(31);
        let all_mu = [-3.0, -1.7, 0.9, -0.5, 2.0, -2.2, 0.3, 1.4];
        let all_sd = [1.2, 0.3, 0.25, 0.9, 0.02, 2.0, 0.5, 0.1];
        let mut banded_seen = 0;
        for i in 0..1500 {
            let (u, area) = (all_mu[i % 8] + 0.4 * rng.normal(), rng.range(30.0, 250.0));
            let o = obs_for(&mut rng, &law, u, area, 1.1e-3);
            for k in 1..=MAX_COMPONENTS {
                let w: Vec<f64> = (0..k).map(|j| 1.0 + j as f64).collect();
                let ln_w: Vec<f64> = w.iter().map(|v| v.ln()).collect();
                let c = Comps {
                    w: &w,
                    ln_w: &ln_w,
                    mu: &all_mu[..k],
                    sd: &all_sd[..k],
                };
                let (mut q, mut eu, mut vu) = ([0.0; 8], [0.0; 8], [0.0; 8]);
                let mut modes = [f64::NAN; 8];
                let got = posteriors_warm(
                    &o,
                    &c,
                    &mut q[..k],
                    &mut eu[..k],
                    &mut vu[..k],
                    &mut modes[..k],
                );
                let mut raws = [Raw::ZERO; 8];
                let mut ref_modes = [f64::NAN; 8];
                for j in 0..k {
                    raws[j] = raw_term(&o, all_mu[j], all_sd[j], &mut ref_modes[j]);
                    let (_, tau) = prior_v(&o, all_mu[j], all_sd[j]);
                    banded_seen += usize::from(banded_regime(&o, tau));
                }
                let (mut rq, mut reu, mut rvu) = ([0.0; 8], [0.0; 8], [0.0; 8]);
                let want = combine(
                    &o,
                    &c,
                    &raws[..k],
                    &mut rq[..k],
                    &mut reu[..k],
                    &mut rvu[..k],
                );
                assert_eq!(got.0, want.0);
                assert_eq!(got.1.to_bits(), want.1.to_bits(), "{o:?} k {k}");
                for j in 0..k {
                    assert_eq!(q[j].to_bits(), rq[j].to_bits());
                    assert_eq!(eu[j].to_bits(), reu[j].to_bits());
                    assert_eq!(vu[j].to_bits(), rvu[j].to_bits());
                    assert_eq!(modes[j].to_bits(), ref_modes[j].to_bits());
                }
            }
        }
        assert!(banded_seen > 100, "{banded_seen}");
    }

    /// The AVX2 build of the E-step's block sums is the generic one bit for bit: soft,
    /// stiff (the banded rule), D ≤ 0 and outlier events under a broad and a narrow
    /// component, cold and warm-started.
    #[test]
    fn avx2_sums_are_the_generic_ones() {
        let means = [0.9, -1.7, -3.0, 2.5];
        let obs = cycled_obs(5, 3000, &means, 0.4, (30.0, 250.0), |_| 1.1e-3);
        assert!(obs.iter().any(|o| o.d <= 0.0));
        let c = THREE.comps();
        let mut m1 = vec![f64::NAN; obs.len() * 3];
        let mut m2 = m1.clone();
        let generic_cold = block_sums_generic(&obs, &c, &mut m1, true);
        assert!(generic_cold.ll.is_finite());
        let generic_warm = block_sums_generic(&obs, &c, &mut m1, true);
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2.
            let (cold, warm) = unsafe {
                (
                    block_sums_avx2(&obs, &c, &mut m2, true),
                    block_sums_avx2(&obs, &c, &mut m2, true),
                )
            };
            assert_eq!(sums_bits(&cold), sums_bits(&generic_cold));
            assert_eq!(sums_bits(&warm), sums_bits(&generic_warm));
            assert_eq!(
                m1.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                m2.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
            );
            return;
        }
        // Without AVX2 the dispatch takes the generic code.
        assert_eq!(
            sums_bits(&block_sums(&obs, &c, &mut m2, true)),
            sums_bits(&generic_cold)
        );
    }

    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]
        /// Small and odd event sets (3–60 events; D from well below 0 to 0.2, repeated
        /// values, errors from the smallest accepted to huge, areas 20–300 µm²), 1–4
        /// components, polished and not: the fit returns finite weights summing to 1,
        /// finite means, sds at or above the floor and a finite likelihood. Where both
        /// runs converged and the model explains the events (mean ln p above −50; the
        /// scenes give +3 to +5), the polished likelihood is not below plain EM's by
        /// more than 1e-6 of its size. Where events measured to 1e-6 lie far from every
        /// component, ln p is −10² to −10⁶ per event and both stop at a gain of 1e-9 on a
        /// flat, rugged likelihood (a few such sets keep EM creeping to `max_iter`, with
        /// or without the polish), at points that differ by a few 1e-6 of it.
        #[test]
        fn small_and_odd_event_sets_fit_finitely(
            raw in prop::collection::vec((-0.02f64..0.2, 20.0f64..300.0, prop::sample::select(vec![MIN_SD_D, 1e-4, 1.1e-3, 0.05])), 3..60),
            dup in 0usize..3,
            k in 1usize..5,
        ) {
            let law = DirectLaw::default();
            let ln_scale = crate::physics::laws::ln_scale(4.713, 0.08, 20.0);
            let mut obs: Vec<DeformObs> = raw
                .iter()
                .map(|&(d, a, sd)| DeformObs::new(&law, d, a, 20.0, ln_scale, sd).unwrap())
                .collect();
            // Repeated events (a degenerate component's favourite).
            for _ in 0..dup {
                obs.push(obs[0]);
                obs.push(obs[0]);
            }
            let starts = default_starts(&obs, k, None);
            prop_assume!(!starts.is_empty());
            let em = DeconvOptions { polish: false, ..DeconvOptions::default() };
            let a = fit_from_starts(&obs, &starts, &em).unwrap();
            let b = fit_from_starts(&obs, &starts, &DeconvOptions::default()).unwrap();
            for f in [&a, &b] {
                let m = &f.model;
                prop_assert!(f.log_likelihood.is_finite(), "{f:?}");
                prop_assert!((m.weights().iter().sum::<f64>() - 1.0).abs() < 1e-9, "{f:?}");
                prop_assert!(m.weights().iter().all(|w| w.is_finite() && *w > 0.0), "{f:?}");
                prop_assert!(m.means().iter().all(|v| v.is_finite()), "{f:?}");
                prop_assert!(m.sds().iter().all(|s| s.is_finite() && *s >= 0.01 - 1e-12), "{f:?}");
            }
            let explained = a.log_likelihood > -50.0;
            prop_assert!(
                !(a.converged && b.converged && explained)
                    || b.log_likelihood >= a.log_likelihood - 1e-6 * a.log_likelihood.abs().max(1.0),
                "polished {} ({} steps, converged {}) vs EM {} ({} steps, converged {})",
                b.log_likelihood, b.n_iter, b.converged, a.log_likelihood, a.n_iter, a.converged
            );
        }
    }

    #[test]
    fn hostile_observations_stay_finite() {
        let law = DirectLaw::default();
        for &d in &[-0.05, -1e-3, 0.0, 1e-9, 1e-3, 0.5, 5.0] {
            for &sd_d in &[MIN_SD_D, 1e-3, 0.5] {
                let o = DeformObs::new(&law, d, 100.0, 20.0, 0.0, sd_d).unwrap();
                for &(mu, sd) in &[(-30.0, 0.01), (0.0, 1.0), (30.0, 5.0), (1.0, 1e-6)] {
                    let t = component_term(&o, mu, sd);
                    assert!(
                        t.log_like.is_finite()
                            && t.mean_u.is_finite()
                            && t.var_u.is_finite()
                            && t.var_u >= 0.0,
                        "{o:?} {mu} {sd}: {t:?}"
                    );
                }
            }
        }
        assert!(DeformObs::new(&law, f64::NAN, 100.0, 20.0, 0.0, 1e-3).is_none());
        assert!(DeformObs::new(&law, 0.01, 0.0, 20.0, 0.0, 1e-3).is_none());
        assert_eq!(
            refine(
                &[],
                &Gmm::new(vec![1.0], vec![0.0], vec![1.0]).unwrap(),
                &DeconvOptions::default()
            ),
            Err(MixtureError::Empty)
        );
    }
}
