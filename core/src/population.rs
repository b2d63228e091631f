//! Population statistics: the straight-line fit D = s·A + c of the collective law
//! (batch and streaming), the population K with its confidence interval, the Student-t
//! quantile it needs, and a streaming median of the per-event direct-law ln K.
//!
//! Why this module exists: step 4 of the paper's combined fitting (SCIENCE §6) reads a
//! class's K from the slope of its D(A) regression, `K̂ = a·(s·L²)^(−b)`; the live
//! service does the same per class as events arrive and reports the running median of
//! the direct-law K next to it (Jensen: the two differ, report both). Everything here
//! is allocation-free per update and never returns NaN or ±∞: where a number cannot be
//! had (too few points, all A equal, a non-positive slope) the answer is `None` or a
//! flag.
//!
//! Units: A in µm², D dimensionless, slope s in 1/µm², intercept in units of D.

use crate::physics::CollectiveLaw;

/// Errors of the population statistics: an option out of its range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PopulationError {
    #[error("{name} = {value} is invalid: {why}")]
    InvalidOption {
        name: &'static str,
        value: f64,
        why: &'static str,
    },
}

fn invalid(name: &'static str, value: f64, why: &'static str) -> PopulationError {
    PopulationError::InvalidOption { name, value, why }
}

/// A weighted least-squares line D = slope·A + intercept.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LineFit {
    /// s, 1/µm².
    pub slope: f64,
    /// c, units of D.
    pub intercept: f64,
    /// Standard error of the slope, `sqrt(SS_res/(W − 2) / S_AA)`; `None` when W ≤ 2
    /// (no residual degrees of freedom).
    pub slope_se: Option<f64>,
    /// Number of points used (positive weight).
    pub n: usize,
    /// Total weight W = Σ wᵢ (= n without weights); the residual dof is W − 2.
    pub weight_sum: f64,
    /// Coefficient of determination 1 − SS_res/SS_tot; 1 when SS_tot = 0 (all D equal
    /// and fitted exactly).
    pub r2: f64,
}

impl LineFit {
    /// Residual degrees of freedom W − 2 (may be ≤ 0).
    pub fn dof(&self) -> f64 {
        self.weight_sum - 2.0
    }
}

/// Weighted least squares D = s·A + c over the points (aᵢ, dᵢ) with weights wᵢ (all 1
/// when `w` is `None`).
///
/// Formulas (centred, two-pass: stable for A = 1e6 + small):
/// `W = Σw`, `Ā = Σw·a/W`, `D̄ = Σw·d/W`, `S_AA = Σw·(a − Ā)²`, `S_AD = Σw·(a − Ā)(d − D̄)`,
/// `s = S_AD/S_AA`, `c = D̄ − s·Ā`, `SS_res = Σw·(d − c − s·a)²`,
/// `se(s) = sqrt(SS_res/(W − 2)/S_AA)`, `r² = 1 − SS_res/Σw·(d − D̄)²`.
///
/// **Weights are frequency weights**: wᵢ = 2 means the same as two copies of the
/// point, so the residual dof is W − 2 (not n − 2). Inverse-variance weights with an
/// arbitrary scale would need an effective n instead; don't pass those.
///
/// Points with weight 0 are ignored. `None` when the slices differ in length, a value
/// or weight is not finite, a weight is negative, fewer than 2 points have positive
/// weight, or all their A are equal (no slope).
pub fn fit_line(a: &[f64], d: &[f64], w: Option<&[f64]>) -> Option<LineFit> {
    if a.len() != d.len() || w.is_some_and(|w| w.len() != a.len()) {
        return None;
    }
    let wt = |i: usize| w.map_or(1.0, |w| w[i]);
    let mut n = 0usize;
    let mut sw = 0.0;
    let mut first_a = None;
    let mut all_equal = true;
    for i in 0..a.len() {
        let wi = wt(i);
        if !(a[i].is_finite() && d[i].is_finite() && wi.is_finite() && wi >= 0.0) {
            return None;
        }
        if wi > 0.0 {
            n += 1;
            sw += wi;
            match first_a {
                None => first_a = Some(a[i]),
                Some(f) => all_equal &= a[i] == f,
            }
        }
    }
    if n < 2 || all_equal || !(sw.is_finite() && sw > 0.0) {
        return None;
    }
    let (mut ma, mut md) = (0.0, 0.0);
    for i in 0..a.len() {
        ma += wt(i) * a[i];
        md += wt(i) * d[i];
    }
    ma /= sw;
    md /= sw;
    // Second pass for the correction of the means, then the centred sums.
    let (mut ca, mut cd) = (0.0, 0.0);
    for i in 0..a.len() {
        ca += wt(i) * (a[i] - ma);
        cd += wt(i) * (d[i] - md);
    }
    ma += ca / sw;
    md += cd / sw;
    let (mut saa, mut sad, mut sdd) = (0.0, 0.0, 0.0);
    for i in 0..a.len() {
        let (da, dd) = (a[i] - ma, d[i] - md);
        saa += wt(i) * da * da;
        sad += wt(i) * da * dd;
        sdd += wt(i) * dd * dd;
    }
    if !(saa > 0.0 && saa.is_finite()) {
        return None;
    }
    let slope = sad / saa;
    let intercept = md - slope * ma;
    let mut ss_res = 0.0;
    for i in 0..a.len() {
        // Residual about the centred line: (d − D̄) − s·(a − Ā) avoids c + s·a cancelling.
        let r = (d[i] - md) - slope * (a[i] - ma);
        ss_res += wt(i) * r * r;
    }
    finish(slope, intercept, ss_res, saa, sdd, n, sw)
}

fn finish(
    slope: f64,
    intercept: f64,
    ss_res: f64,
    saa: f64,
    sdd: f64,
    n: usize,
    sw: f64,
) -> Option<LineFit> {
    if !(slope.is_finite() && intercept.is_finite()) {
        return None;
    }
    let ss_res = ss_res.max(0.0);
    let dof = sw - 2.0;
    let slope_se = if dof > 0.0 {
        Some((ss_res / dof / saa).sqrt()).filter(|v| v.is_finite())
    } else {
        None
    };
    let r2 = if sdd > 0.0 {
        (1.0 - ss_res / sdd).clamp(0.0, 1.0)
    } else {
        1.0
    };
    Some(LineFit {
        slope,
        intercept,
        slope_se,
        n,
        weight_sum: sw,
        r2,
    })
}

/// Streaming weighted least squares D = s·A + c with optional exponential forgetting.
///
/// State: total weight W, weighted means Ā, D̄ and centred co-moments S_AA, S_AD, S_DD,
/// updated Welford-style (West 1979) for a point (a, d, w):
/// ```text
/// W, S_AA, S_AD, S_DD ← φ·(…)                      forgetting, φ ∈ (0, 1]
/// W ← W + w;  δa = a − Ā;  Ā ← Ā + (w/W)·δa;  δd = d − D̄;  D̄ ← D̄ + (w/W)·δd
/// S_AA += w·δa·(a − Ā);  S_AD += w·δa·(d − D̄);  S_DD += w·δd·(d − D̄)
/// ```
/// With φ = 1 this equals [`fit_line`] on all points; with φ < 1 it equals
/// [`fit_line`] with weights wᵢ·φ^(n−i) (memory ≈ 1/(1 − φ) points). The same
/// frequency-weight convention holds (dof = W − 2, so with forgetting the dof is that
/// of the effective weight). `SS_res = S_DD − S_AD²/S_AA` (clamped ≥ 0).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RunningLineFit {
    phi: f64,
    w: f64,
    ma: f64,
    md: f64,
    saa: f64,
    sad: f64,
    sdd: f64,
    n: usize,
    /// First A seen, and whether every A since equals it (exactly: no slope).
    a0: f64,
    all_equal: bool,
    rejected: u64,
}

impl RunningLineFit {
    /// # Errors
    /// φ not in (0, 1].
    pub fn new(phi: f64) -> Result<Self, PopulationError> {
        if !(phi > 0.0 && phi <= 1.0) {
            return Err(invalid("forgetting factor φ", phi, "must be in (0, 1]"));
        }
        Ok(RunningLineFit {
            phi,
            w: 0.0,
            ma: 0.0,
            md: 0.0,
            saa: 0.0,
            sad: 0.0,
            sdd: 0.0,
            n: 0,
            a0: 0.0,
            all_equal: true,
            rejected: 0,
        })
    }

    /// Forgets every point (keeps φ): as new.
    pub fn reset(&mut self) {
        *self = RunningLineFit {
            phi: self.phi,
            w: 0.0,
            ma: 0.0,
            md: 0.0,
            saa: 0.0,
            sad: 0.0,
            sdd: 0.0,
            n: 0,
            a0: 0.0,
            all_equal: true,
            rejected: 0,
        };
    }

    /// Adds a point. Returns `false` (and counts it in [`RunningLineFit::rejected`]) for
    /// a non-finite a or d or a weight that is not finite and > 0.
    pub fn update(&mut self, a: f64, d: f64, w: f64) -> bool {
        if !(a.is_finite() && d.is_finite() && w.is_finite() && w > 0.0) {
            self.rejected += 1;
            return false;
        }
        if self.n == 0 {
            self.a0 = a;
        } else if a != self.a0 {
            self.all_equal = false;
        }
        self.w *= self.phi;
        self.saa *= self.phi;
        self.sad *= self.phi;
        self.sdd *= self.phi;
        self.w += w;
        let f = w / self.w;
        let da = a - self.ma;
        self.ma += f * da;
        let dd = d - self.md;
        self.md += f * dd;
        self.saa += w * da * (a - self.ma);
        self.sad += w * da * (d - self.md);
        self.sdd += w * dd * (d - self.md);
        self.n += 1;
        true
    }

    /// Points accepted so far.
    pub fn n(&self) -> usize {
        self.n
    }
    /// Points rejected by [`RunningLineFit::update`].
    pub fn rejected(&self) -> u64 {
        self.rejected
    }
    /// Current effective weight W.
    pub fn weight_sum(&self) -> f64 {
        self.w
    }

    /// The current line; `None` as for [`fit_line`] (fewer than 2 points, all A equal).
    pub fn fit(&self) -> Option<LineFit> {
        if self.n < 2 || self.all_equal || !(self.saa > 0.0) {
            return None;
        }
        let slope = self.sad / self.saa;
        let intercept = self.md - slope * self.ma;
        let ss_res = self.sdd - self.sad * slope;
        finish(slope, intercept, ss_res, self.saa, self.sdd, self.n, self.w)
    }
}

/// The persisted form of a [`RunningLineFit`] (the sorter's state file,
/// [`crate::sorter::state`]): its accumulators by name. [`RunningLineFit::from_state`]
/// continues exactly where [`RunningLineFit::state`] left off.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunningLineState {
    /// Forgetting factor φ ∈ (0, 1].
    pub phi: f64,
    /// Effective weight W ≥ 0.
    pub weight_sum: f64,
    /// Weighted means Ā (µm²) and D̄.
    pub mean_a: f64,
    pub mean_d: f64,
    /// Centred co-moments S_AA ≥ 0, S_AD, S_DD ≥ 0.
    pub s_aa: f64,
    pub s_ad: f64,
    pub s_dd: f64,
    /// Points accepted.
    pub n: u64,
    /// First A seen, and whether every A since equals it.
    pub first_a: f64,
    pub all_a_equal: bool,
    /// Points rejected (non-finite).
    pub rejected: u64,
}

impl RunningLineFit {
    /// The accumulators, to persist.
    pub fn state(&self) -> RunningLineState {
        RunningLineState {
            phi: self.phi,
            weight_sum: self.w,
            mean_a: self.ma,
            mean_d: self.md,
            s_aa: self.saa,
            s_ad: self.sad,
            s_dd: self.sdd,
            n: self.n as u64,
            first_a: self.a0,
            all_a_equal: self.all_equal,
            rejected: self.rejected,
        }
    }

    /// The fit [`RunningLineFit::state`] described.
    ///
    /// # Errors
    /// φ not in (0, 1], an accumulator not finite, W, S_AA or S_DD negative, or n too
    /// large for this platform: the error names it.
    pub fn from_state(s: &RunningLineState) -> Result<Self, PopulationError> {
        let mut f = RunningLineFit::new(s.phi)?;
        for (name, v) in [
            ("weight_sum", s.weight_sum),
            ("s_aa", s.s_aa),
            ("s_dd", s.s_dd),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(invalid(name, v, "must be finite and ≥ 0"));
            }
        }
        for (name, v) in [
            ("mean_a", s.mean_a),
            ("mean_d", s.mean_d),
            ("s_ad", s.s_ad),
            ("first_a", s.first_a),
        ] {
            if !v.is_finite() {
                return Err(invalid(name, v, "must be finite"));
            }
        }
        let n = usize::try_from(s.n).map_err(|_| invalid("n", s.n as f64, "too large"))?;
        f.w = s.weight_sum;
        f.ma = s.mean_a;
        f.md = s.mean_d;
        f.saa = s.s_aa;
        f.sad = s.s_ad;
        f.sdd = s.s_dd;
        f.n = n;
        f.a0 = s.first_a;
        f.all_equal = s.all_a_equal;
        f.rejected = s.rejected;
        Ok(f)
    }
}

/// The collective-law K of a population with its confidence interval.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CollectiveK {
    /// K (N/m) from the slope; `None` when the slope is ≤ 0.
    pub k: Option<f64>,
    /// Lower bound of the CI on K, from the upper slope bound; `None` when that bound
    /// is ≤ 0 too or no CI is available.
    pub ci_lo: Option<f64>,
    /// Upper bound of the CI on K, from the lower slope bound; `None` when that bound
    /// is ≤ 0 (`upper_unbounded`) or no CI is available.
    pub ci_hi: Option<f64>,
    /// The lower slope bound is ≤ 0: the data do not exclude an infinitely stiff
    /// population.
    pub upper_unbounded: bool,
    /// No CI: the fit has no residual dof (W ≤ 2).
    pub no_interval: bool,
    /// (slope − t·se, slope + t·se), 1/µm².
    pub slope_interval: Option<(f64, f64)>,
    /// t_{(1+level)/2, W−2}.
    pub t_quantile: Option<f64>,
    pub level: f64,
}

impl CollectiveK {
    /// Both CI bounds when both are finite.
    pub fn ci(&self) -> Option<(f64, f64)> {
        Some((self.ci_lo?, self.ci_hi?))
    }
}

/// K of a population from its D(A) line and the collective law (SCIENCE §5):
/// `ln K = ln a − b·ln(s·L²) + ln(η·Q/L²)` (`ln_scale` from
/// [`crate::physics::laws::ln_scale`], L = `channel_width_um` in µm).
///
/// CI at `level` (e.g. 0.95): the slope interval s ± t·se with t the Student-t
/// quantile at (1 + level)/2 with W − 2 dof, mapped through the law. K falls with s, so
/// the **lower** K bound comes from the **upper** slope bound. When the lower slope
/// bound is ≤ 0 the upper K bound is unbounded: `ci_hi = None`, `upper_unbounded`.
/// Never inf or NaN: K values are exp of ln K clamped to ±700.
///
/// # Errors
/// `level` not in (0, 1), `channel_width_um` not finite and > 0, `ln_scale` not finite.
pub fn collective_k(
    fit: &LineFit,
    law: &CollectiveLaw,
    channel_width_um: f64,
    ln_scale: f64,
    level: f64,
) -> Result<CollectiveK, PopulationError> {
    if !(level > 0.0 && level < 1.0) {
        return Err(invalid("confidence level", level, "must be in (0, 1)"));
    }
    if !(channel_width_um.is_finite() && channel_width_um > 0.0) {
        return Err(invalid(
            "channel width (µm)",
            channel_width_um,
            "must be finite and > 0",
        ));
    }
    if !ln_scale.is_finite() {
        return Err(invalid("ln_scale", ln_scale, "must be finite"));
    }
    let k_of = |s: f64| {
        law.ln_k(s, channel_width_um, ln_scale)
            .map(|l| l.clamp(-700.0, 700.0).exp())
    };
    let k = k_of(fit.slope);
    let t = fit
        .slope_se
        .and_then(|_| student_t_quantile(0.5 * (1.0 + level), fit.dof()));
    let mut out = CollectiveK {
        k,
        ci_lo: None,
        ci_hi: None,
        upper_unbounded: false,
        no_interval: true,
        slope_interval: None,
        t_quantile: t,
        level,
    };
    if let (Some(se), Some(t)) = (fit.slope_se, t) {
        let (lo, hi) = (fit.slope - t * se, fit.slope + t * se);
        out.no_interval = false;
        out.slope_interval = Some((lo, hi));
        out.ci_lo = k_of(hi);
        out.ci_hi = k_of(lo);
        out.upper_unbounded = out.ci_hi.is_none();
    }
    Ok(out)
}

// ---------------------------------------------------------------------------------
// Student t

/// ln Γ(x) for x > 0 (Lanczos, g = 7, 9 terms; relative error ~1e-15).
fn ln_gamma(x: f64) -> f64 {
    const G: f64 = 7.0;
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        // Reflection.
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = C[0];
    let t = x + G + 0.5;
    for (i, c) in C.iter().enumerate().skip(1) {
        a += c / (x + i as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// Regularised incomplete beta I_x(a, b), continued fraction (modified Lentz).
fn beta_inc(a: f64, b: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    if x >= 1.0 {
        return 1.0;
    }
    let ln_front = ln_gamma(a + b) - ln_gamma(a) - ln_gamma(b) + a * x.ln() + b * (1.0 - x).ln();
    let front = ln_front.exp();
    if x < (a + 1.0) / (a + b + 2.0) {
        front * beta_cf(a, b, x) / a
    } else {
        1.0 - front * beta_cf(b, a, 1.0 - x) / b
    }
}

fn beta_cf(a: f64, b: f64, x: f64) -> f64 {
    const TINY: f64 = 1e-300;
    let (qab, qap, qam) = (a + b, a + 1.0, a - 1.0);
    let mut c = 1.0;
    let mut d = 1.0 - qab * x / qap;
    if d.abs() < TINY {
        d = TINY;
    }
    d = 1.0 / d;
    let mut h = d;
    for m in 1..100_000 {
        let m = m as f64;
        let m2 = 2.0 * m;
        let aa = m * (b - m) * x / ((qam + m2) * (a + m2));
        d = 1.0 + aa * d;
        if d.abs() < TINY {
            d = TINY;
        }
        c = 1.0 + aa / c;
        if c.abs() < TINY {
            c = TINY;
        }
        d = 1.0 / d;
        h *= d * c;
        let aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2));
        d = 1.0 + aa * d;
        if d.abs() < TINY {
            d = TINY;
        }
        c = 1.0 + aa / c;
        if c.abs() < TINY {
            c = TINY;
        }
        d = 1.0 / d;
        let del = d * c;
        h *= del;
        if (del - 1.0).abs() < 1e-15 {
            break;
        }
    }
    h
}

/// Student-t CDF P(T ≤ t) with ν > 0 degrees of freedom (ν may be fractional):
/// `P(T > |t|) = ½·I_{ν/(ν+t²)}(ν/2, ½)`.
pub fn student_t_cdf(t: f64, nu: f64) -> f64 {
    if t.is_nan() || !(nu > 0.0) {
        return f64::NAN;
    }
    if nu.is_infinite() {
        return 0.5 * erfc(-t / std::f64::consts::SQRT_2);
    }
    let tail = 0.5 * beta_inc(0.5 * nu, 0.5, nu / (nu + t * t));
    if t > 0.0 {
        1.0 - tail
    } else {
        tail
    }
}

/// Complementary error function, to double precision (`libm`'s port of FreeBSD's
/// msun `erfc`, < 1 ulp): the censored terms of the mixtures' likelihoods
/// (`mixture::ln_normal_sf`) and the ν = ∞ limit of [`student_t_cdf`].
pub fn erfc(x: f64) -> f64 {
    libm::erfc(x)
}

/// Standard normal quantile (Acklam's rational approximation, relative error
/// < 1.2e-9), p in (0, 1).
fn normal_quantile(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    let pl = 0.02425;
    if p < pl {
        let q = (-2.0 * p.ln()).sqrt();
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    } else if p <= 1.0 - pl {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    } else {
        -normal_quantile(1.0 - p)
    }
}

/// Student-t quantile t_{p,ν}: the t with P(T ≤ t) = p, for p in (0, 1) and ν > 0
/// (fractional allowed; ν = +∞ gives the normal quantile). `None` outside that domain.
///
/// Closed forms for ν = 1 (`tan(π(p − ½))`) and ν = 2 (`(2p − 1)/sqrt(2p(1 − p))`);
/// otherwise the CDF ([`student_t_cdf`], incomplete beta) is inverted by bisection to
/// ~1e-12 relative, bracketed from the normal quantile. ν = ∞ uses Acklam's normal
/// quantile (relative error < 1.2e-9).
pub fn student_t_quantile(p: f64, nu: f64) -> Option<f64> {
    if !(p > 0.0 && p < 1.0 && nu > 0.0) {
        return None;
    }
    if nu.is_infinite() {
        return Some(normal_quantile(p));
    }
    if nu == 1.0 {
        return Some((std::f64::consts::PI * (p - 0.5)).tan());
    }
    if nu == 2.0 {
        return Some((2.0 * p - 1.0) / (2.0 * p * (1.0 - p)).sqrt());
    }
    if p < 0.5 {
        return student_t_quantile(1.0 - p, nu).map(|t| -t);
    }
    if p == 0.5 {
        return Some(0.0);
    }
    // The t quantile is above the normal one for p > ½.
    let (mut lo, mut hi) = (
        normal_quantile(p).max(0.0) * 0.999,
        normal_quantile(p).max(1.0),
    );
    while student_t_cdf(hi, nu) < p {
        lo = hi;
        hi *= 2.0;
        if !hi.is_finite() {
            return None;
        }
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if student_t_cdf(mid, nu) < p {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo <= 1e-13 * hi {
            break;
        }
    }
    Some(0.5 * (lo + hi))
}

// ---------------------------------------------------------------------------------
// Streaming median

/// Streaming median (and quantiles) of ln K from a fixed-bin histogram.
///
/// Bins of width `bin_width` cover `[lo, hi)`; values below/above go to an underflow/
/// overflow count. Memory is allocated once at construction; an update is one
/// increment. The q-quantile is the order statistic of 0-based rank r = q·(n − 1),
/// located in its bin and interpolated linearly within it (rank r ↦
/// `lo_bin + width·(r − before + ½)/count_bin`). **Resolution**: when the rank falls
/// inside the range, the answer is within one bin width of the exact order statistic
/// (for an odd count, the exact median); for an even count the exact median
/// (x₍ₙ/₂₎ + x₍ₙ/₂₊₁₎)/2 is additionally up to half the gap between the two middle
/// values away. With the defaults ([`HistogramMedian::for_ln_k`]: ln K in
/// [ln 1e-4, ln 1e3) N/m, width 0.001) K is resolved to 0.1 %.
#[derive(Debug, Clone, PartialEq)]
pub struct HistogramMedian {
    lo: f64,
    width: f64,
    counts: Vec<u64>,
    under: u64,
    over: u64,
    n: u64,
    rejected: u64,
}

/// A quantile from [`HistogramMedian`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct HistQuantile {
    pub value: f64,
    /// The rank fell into the underflow or overflow: `value` is the range bound, the
    /// true value lies beyond it.
    pub clipped: bool,
}

impl HistogramMedian {
    /// # Errors
    /// Bounds not finite or `lo ≥ hi`, width not finite and > 0, or more than 10⁷ bins.
    pub fn new(lo: f64, hi: f64, bin_width: f64) -> Result<Self, PopulationError> {
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return Err(invalid(
                "histogram lower bound",
                lo,
                "bounds must be finite with lo < hi",
            ));
        }
        if !(bin_width.is_finite() && bin_width > 0.0) {
            return Err(invalid("bin width", bin_width, "must be finite and > 0"));
        }
        let nb = ((hi - lo) / bin_width).ceil();
        if !(1.0..=1e7).contains(&nb) {
            return Err(invalid("bin count", nb, "must be between 1 and 1e7"));
        }
        Ok(HistogramMedian {
            lo,
            width: bin_width,
            counts: vec![0; nb as usize],
            under: 0,
            over: 0,
            n: 0,
            rejected: 0,
        })
    }

    /// ln K (N/m) in [ln 1e-4, ln 1e3) with bins of 0.001 (K to 0.1 %): 16 119 bins.
    pub fn for_ln_k() -> Self {
        Self::new(1e-4f64.ln(), 1e3f64.ln(), 1e-3).expect("valid constants")
    }

    pub fn bin_width(&self) -> f64 {
        self.width
    }

    /// Forgets every value, in place (no allocation).
    pub fn reset(&mut self) {
        self.counts.iter_mut().for_each(|c| *c = 0);
        (self.under, self.over, self.n, self.rejected) = (0, 0, 0, 0);
    }

    pub fn count(&self) -> u64 {
        self.n
    }
    /// Non-finite values given to [`HistogramMedian::update`] (ignored).
    pub fn rejected(&self) -> u64 {
        self.rejected
    }

    /// Adds a value; non-finite values are counted as rejected and ignored.
    pub fn update(&mut self, x: f64) {
        if !x.is_finite() {
            self.rejected += 1;
            return;
        }
        let b = ((x - self.lo) / self.width).floor();
        if b < 0.0 {
            self.under += 1;
        } else if b >= self.counts.len() as f64 {
            self.over += 1;
        } else {
            self.counts[b as usize] += 1;
        }
        self.n += 1;
    }

    /// The median, `None` when empty.
    pub fn median(&self) -> Option<HistQuantile> {
        self.quantile(0.5)
    }

    /// The q-quantile (q in [0, 1]), `None` when empty or q outside [0, 1].
    pub fn quantile(&self, q: f64) -> Option<HistQuantile> {
        if self.n == 0 || !(0.0..=1.0).contains(&q) {
            return None;
        }
        let r = q * (self.n - 1) as f64;
        if r < self.under as f64 {
            return Some(HistQuantile {
                value: self.lo,
                clipped: true,
            });
        }
        let mut before = self.under as f64;
        for (b, &c) in self.counts.iter().enumerate() {
            let c = c as f64;
            if c > 0.0 && r < before + c {
                let frac = (r.floor() - before + 0.5) / c;
                return Some(HistQuantile {
                    value: self.lo + self.width * (b as f64 + frac),
                    clipped: false,
                });
            }
            before += c;
        }
        Some(HistQuantile {
            value: self.lo + self.width * self.counts.len() as f64,
            clipped: true,
        })
    }
}

/// The persisted form of a [`HistogramMedian`]: its range and its non-empty bins.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HistogramState {
    /// Lower bound of bin 0 and the bin width (x units).
    pub lo: f64,
    pub width: f64,
    /// Number of bins.
    pub bins: u64,
    /// Values below `lo`, at or above the last bin, all accepted, non-finite rejected.
    pub under: u64,
    pub over: u64,
    pub n: u64,
    pub rejected: u64,
    /// `[bin, count]` of every non-empty bin, bins increasing.
    pub counts: Vec<(u64, u64)>,
}

impl HistogramMedian {
    /// The range and the non-empty bins, to persist.
    pub fn state(&self) -> HistogramState {
        let counts = self
            .counts
            .iter()
            .enumerate()
            .filter(|(_, c)| **c > 0)
            .map(|(b, c)| (b as u64, *c))
            .collect();
        HistogramState {
            lo: self.lo,
            width: self.width,
            bins: self.counts.len() as u64,
            under: self.under,
            over: self.over,
            n: self.n,
            rejected: self.rejected,
            counts,
        }
    }

    /// Loads `s` into this histogram, which must have the same range (`lo`, `width`,
    /// `bins` exactly, as written by [`HistogramMedian::state`]).
    ///
    /// # Errors
    /// A different range, a bin out of range or repeated, or `n` not the sum of the
    /// counts: the error names the item.
    pub fn load_state(&mut self, s: &HistogramState) -> Result<(), PopulationError> {
        if s.lo != self.lo || !s.lo.is_finite() {
            return Err(invalid(
                "lo",
                s.lo,
                "must equal this histogram's lower bound",
            ));
        }
        if s.width != self.width || !s.width.is_finite() {
            return Err(invalid(
                "width",
                s.width,
                "must equal this histogram's bin width",
            ));
        }
        if s.bins != self.counts.len() as u64 {
            return Err(invalid(
                "bins",
                s.bins as f64,
                "must equal this histogram's bin count",
            ));
        }
        let mut counts = vec![0u64; self.counts.len()];
        let mut total = s.under.checked_add(s.over);
        let mut prev: Option<u64> = None;
        for &(b, c) in &s.counts {
            if b >= s.bins || prev.is_some_and(|p| b <= p) {
                return Err(invalid(
                    "counts",
                    b as f64,
                    "bin out of range or not increasing",
                ));
            }
            prev = Some(b);
            counts[b as usize] = c;
            total = total.and_then(|t| t.checked_add(c));
        }
        if total != Some(s.n) {
            return Err(invalid(
                "n",
                s.n as f64,
                "must equal under + over + the sum of the counts",
            ));
        }
        self.counts = counts;
        self.under = s.under;
        self.over = s.over;
        self.n = s.n;
        self.rejected = s.rejected;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// erfc against tabulated values (Abramowitz & Stegun 7.1; the far tail from the
    /// continued fraction, Mathematica to 16 digits): relative error below 1e-14, also
    /// deep in the tail where the censored likelihood terms live.
    #[test]
    fn erfc_matches_tables_to_double_precision() {
        for (x, want) in [
            (0.0, 1.0),
            (0.5, 0.479_500_122_186_953_5),
            (1.0, 0.157_299_207_050_285_13),
            (-1.0, 1.842_700_792_949_715),
            (2.0, 4.677_734_981_047_266e-3),
            (3.0, 2.209_049_699_858_544e-5),
            (5.0, 1.537_459_794_428_035e-12),
            (10.0, 2.088_487_583_762_545e-45),
        ] {
            let got = erfc(x);
            assert!(
                ((got - want) / want).abs() < 1e-14,
                "erfc({x}) = {got:e}, table {want:e}"
            );
        }
    }
    use crate::physics::laws::ln_scale;
    use crate::rng::Rng;
    use proptest::prelude::*;

    /// Hand-computed example: A = (1, 2, 3, 4), D = (2, 4, 5, 8):
    /// Ā = 2.5, D̄ = 4.75, S_AA = 5, S_AD = 9.5 → s = 1.9, c = 0.0;
    /// residuals (0.1, 0.2, −0.7, 0.4) → SS_res = 0.7, se = sqrt(0.7/2/5) = sqrt(0.07);
    /// SS_tot = 18.75, r² = 1 − 0.7/18.75.
    #[test]
    fn hand_computed_line() {
        let f = fit_line(&[1.0, 2.0, 3.0, 4.0], &[2.0, 4.0, 5.0, 8.0], None).unwrap();
        assert!((f.slope - 1.9).abs() < 1e-14);
        assert!(f.intercept.abs() < 1e-14);
        assert!((f.slope_se.unwrap() - 0.07f64.sqrt()).abs() < 1e-14);
        assert!((f.r2 - (1.0 - 0.7 / 18.75)).abs() < 1e-14);
        assert_eq!((f.n, f.weight_sum), (4, 4.0));
        // Frequency weights: weight 2 on a point = the point twice.
        let fw = fit_line(
            &[1.0, 2.0, 3.0, 4.0],
            &[2.0, 4.0, 5.0, 8.0],
            Some(&[1.0, 2.0, 1.0, 1.0]),
        )
        .unwrap();
        let fd = fit_line(&[1.0, 2.0, 2.0, 3.0, 4.0], &[2.0, 4.0, 4.0, 5.0, 8.0], None).unwrap();
        assert!((fw.slope - fd.slope).abs() < 1e-14 && (fw.intercept - fd.intercept).abs() < 1e-14);
        assert!((fw.slope_se.unwrap() - fd.slope_se.unwrap()).abs() < 1e-14);
    }

    #[test]
    fn exact_lines_and_degenerate_inputs() {
        let a: Vec<f64> = (0..10).map(|i| 60.0 + 15.0 * i as f64).collect();
        let d: Vec<f64> = a.iter().map(|x| 1.2e-4 * x - 0.003).collect();
        let f = fit_line(&a, &d, None).unwrap();
        assert!((f.slope - 1.2e-4).abs() < 1e-17 && (f.intercept + 0.003).abs() < 1e-15);
        assert!(f.slope_se.unwrap() < 1e-15 && (f.r2 - 1.0).abs() < 1e-12);
        assert_eq!(fit_line(&[], &[], None), None);
        assert_eq!(fit_line(&[1.0], &[1.0], None), None);
        assert_eq!(
            fit_line(&[2.0, 2.0, 2.0], &[1.0, 2.0, 3.0], None),
            None,
            "all A equal"
        );
        assert_eq!(
            fit_line(&[0.1; 7], &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0], None),
            None
        );
        assert_eq!(fit_line(&[1.0, 2.0], &[1.0], None), None);
        assert_eq!(fit_line(&[1.0, f64::NAN], &[1.0, 2.0], None), None);
        assert_eq!(fit_line(&[1.0, 2.0], &[1.0, 2.0], Some(&[1.0, -1.0])), None);
        assert_eq!(
            fit_line(&[1.0, 2.0, 3.0], &[1.0, 2.0, 9.0], Some(&[1.0, 0.0, 0.0])),
            None,
            "one point with weight"
        );
        // Two points: exact line, no dof, no se.
        let f = fit_line(&[1.0, 3.0], &[1.0, 2.0], None).unwrap();
        assert!((f.slope - 0.5).abs() < 1e-15 && (f.intercept - 0.5).abs() < 1e-15);
        assert_eq!(f.slope_se, None);
        // All D equal: slope 0, r² = 1 by convention.
        let f = fit_line(&[1.0, 2.0, 3.0], &[0.5, 0.5, 0.5], None).unwrap();
        assert_eq!((f.slope, f.r2), (0.0, 1.0));
        // Streaming, same cases.
        let mut r = RunningLineFit::new(1.0).unwrap();
        assert_eq!(r.fit(), None);
        r.update(1.0, 1.0, 1.0);
        assert_eq!(r.fit(), None);
        r.update(1.0, 2.0, 1.0);
        assert_eq!(r.fit(), None, "all A equal");
        assert!(!r.update(f64::NAN, 1.0, 1.0) && !r.update(1.0, 1.0, 0.0));
        assert_eq!(r.rejected(), 2);
        assert!(
            RunningLineFit::new(0.0).is_err()
                && RunningLineFit::new(1.1).is_err()
                && RunningLineFit::new(f64::NAN).is_err()
        );
    }

    /// A = 1e6 + u, u in [0, 1): the same slope as the fit on u alone (a shift of A
    /// changes only the intercept), streaming and batch; naive Σa², Σa·d would lose
    /// every digit (1e12 vs spread 1).
    #[test]
    fn large_offset_tiny_spread() {
        let mut g = Rng::new(3);
        let u: Vec<f64> = (0..5000).map(|_| g.uniform()).collect();
        let d: Vec<f64> = u
            .iter()
            .map(|x| 0.002 * x + 0.01 + 1e-4 * g.normal())
            .collect();
        let a: Vec<f64> = u.iter().map(|x| 1e6 + x).collect();
        let reference = fit_line(&u, &d, None).unwrap();
        let batch = fit_line(&a, &d, None).unwrap();
        let mut s = RunningLineFit::new(1.0).unwrap();
        for i in 0..a.len() {
            s.update(a[i], d[i], 1.0);
        }
        let stream = s.fit().unwrap();
        for f in [batch, stream] {
            // The u = a − 1e6 conversion itself rounds u by up to 1.2e-10, so agreement is
            // to ~1e-8 relative, not machine precision.
            assert!(
                (f.slope / reference.slope - 1.0).abs() < 1e-7,
                "{} vs {}",
                f.slope,
                reference.slope
            );
            assert!((f.slope_se.unwrap() / reference.slope_se.unwrap() - 1.0).abs() < 1e-6);
            assert!((f.r2 - reference.r2).abs() < 1e-6);
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(128))]
        /// Streaming == batch (φ = 1), and with forgetting == batch with weights wᵢ·φ^(n−i);
        /// slope, intercept and slope_se within 1e-9 relative. `signal` adds a DOPC-like
        /// slope (r² near 1 for small scatter) to stress SS_res = S_DD − S_AD²/S_AA.
        #[test]
        fn streaming_equals_batch(
            raw in prop::collection::vec((40.0f64..250.0, -0.01f64..0.08, 0.1f64..5.0), 3..200),
            phi in prop::sample::select(vec![1.0, 0.999, 0.99, 0.9]),
            signal in prop::sample::select(vec![0.0, 1.2e-4]),
            scatter in prop::sample::select(vec![1.0, 0.01]),
        ) {
            let pts: Vec<(f64, f64, f64)> = raw.iter().map(|&(a, d, w)| (a, signal * a + scatter * d, w)).collect();
            let n = pts.len();
            let mut s = RunningLineFit::new(phi).unwrap();
            for &(a, d, w) in &pts { s.update(a, d, w); }
            let a: Vec<f64> = pts.iter().map(|p| p.0).collect();
            let d: Vec<f64> = pts.iter().map(|p| p.1).collect();
            let w: Vec<f64> = pts.iter().enumerate().map(|(i, p)| p.2 * phi.powi((n - 1 - i) as i32)).collect();
            let b = fit_line(&a, &d, Some(&w)).unwrap();
            let f = s.fit().unwrap();
            let rel = |x: f64, y: f64| (x - y).abs() <= 1e-9 * x.abs().max(y.abs()).max(1e-12);
            prop_assert!(rel(f.slope, b.slope), "slope {} vs {}", f.slope, b.slope);
            prop_assert!((f.intercept - b.intercept).abs() <= 1e-9 * b.intercept.abs().max(b.slope.abs() * 250.0).max(1e-12));
            prop_assert!(rel(f.weight_sum, b.weight_sum));
            match (f.slope_se, b.slope_se) {
                (Some(x), Some(y)) => prop_assert!((x - y).abs() <= 1e-9 * y.max(1e-12), "se {} vs {}", x, y),
                (None, None) => {}
                other => prop_assert!(false, "se {:?}", other),
            }
        }

        /// Never NaN: any finite points give a finite fit or None.
        #[test]
        fn never_nan(pts in prop::collection::vec((-1e6f64..1e6, -1e3f64..1e3), 0..20)) {
            let a: Vec<f64> = pts.iter().map(|p| p.0).collect();
            let d: Vec<f64> = pts.iter().map(|p| p.1).collect();
            if let Some(f) = fit_line(&a, &d, None) {
                prop_assert!(f.slope.is_finite() && f.intercept.is_finite() && f.r2.is_finite());
                prop_assert!(f.slope_se.is_none_or(f64::is_finite));
                let c = collective_k(&f, &CollectiveLaw::default(), 20.0, ln_scale(6.3, 0.04, 20.0), 0.95).unwrap();
                prop_assert!([c.k, c.ci_lo, c.ci_hi].iter().all(|v| v.is_none_or(|v| v.is_finite() && v > 0.0)));
            }
        }
    }

    /// Reference quantiles (tables; R qt()): 0.975 at ν = 1, 2, 10, 30, ∞ and more
    /// digits at a few points.
    #[test]
    fn student_t_known_values() {
        for (nu, t) in [
            (1.0, 12.706),
            (2.0, 4.303),
            (10.0, 2.228),
            (30.0, 2.042),
            (f64::INFINITY, 1.960),
        ] {
            let q = student_t_quantile(0.975, nu).unwrap();
            assert!((q - t).abs() < 5e-4, "ν = {nu}: {q}");
        }
        for (p, nu, t) in [
            (0.975, 1.0, 12.706_204_736),
            (0.975, 10.0, 2.228_138_852),
            (0.975, 30.0, 2.042_272_456),
            (0.995, 5.0, 4.032_142_984),
            (0.95, 3.0, 2.353_363_435),
            (0.975, 1000.0, 1.962_339_081),
            (0.975, f64::INFINITY, 1.959_963_985),
            (0.025, 4.0, -2.776_445_105),
        ] {
            let q = student_t_quantile(p, nu).unwrap();
            assert!(
                (q - t).abs() < 1e-8 * t.abs().max(1.0),
                "p {p} ν {nu}: {q} vs {t}"
            );
        }
        assert!((student_t_cdf(1.0, 1.0) - 0.75).abs() < 1e-14, "Cauchy");
        assert!((student_t_cdf(0.0, 7.0) - 0.5).abs() < 1e-15);
        // Fractional ν lies between its neighbours.
        let (a, b, c) = (
            student_t_quantile(0.975, 4.0).unwrap(),
            student_t_quantile(0.975, 4.5).unwrap(),
            student_t_quantile(0.975, 5.0).unwrap(),
        );
        assert!(a > b && b > c);
        assert_eq!(student_t_quantile(0.0, 3.0), None);
        assert_eq!(student_t_quantile(0.5, 0.0), None);
        assert_eq!(student_t_quantile(f64::NAN, 3.0), None);
    }

    /// K and CI on a DOPC-like line: s·L² = 0.049 at L = 20 (K = 0.186 N/m at η 6.3,
    /// Q 0.04). The CI is the law applied to s ± t·se (closed form here).
    #[test]
    fn collective_k_and_interval() {
        let law = CollectiveLaw::default();
        let sc = ln_scale(6.3, 0.04, 20.0);
        let s0 = law.slope_for(0.186, 20.0, sc);
        // Points with a known residual pattern: A = 60..225 in 12 steps, alternating ±e.
        let a: Vec<f64> = (0..12).map(|i| 60.0 + 15.0 * i as f64).collect();
        let d: Vec<f64> = a
            .iter()
            .enumerate()
            .map(|(i, x)| s0 * x + 0.001 + if i % 2 == 0 { 5e-4 } else { -5e-4 })
            .collect();
        let f = fit_line(&a, &d, None).unwrap();
        let c = collective_k(&f, &law, 20.0, sc, 0.95).unwrap();
        let t = student_t_quantile(0.975, 10.0).unwrap();
        assert!((c.t_quantile.unwrap() - t).abs() < 1e-15);
        let k_of = |s: f64| 0.0015 * (s * 400.0f64).powf(-1.75) * sc.exp();
        assert!((c.k.unwrap() / k_of(f.slope) - 1.0).abs() < 1e-12);
        let se = f.slope_se.unwrap();
        assert!((c.ci_lo.unwrap() / k_of(f.slope + t * se) - 1.0).abs() < 1e-12);
        assert!((c.ci_hi.unwrap() / k_of(f.slope - t * se) - 1.0).abs() < 1e-12);
        assert!(c.ci_lo.unwrap() < c.k.unwrap() && c.k.unwrap() < c.ci_hi.unwrap());
        assert!(!c.upper_unbounded && !c.no_interval);
        assert!((c.k.unwrap() - 0.186).abs() < 0.01, "K = {}", c.k.unwrap());

        // A noisy flat population: lower slope bound ≤ 0 → upper K unbounded.
        let d2: Vec<f64> = a
            .iter()
            .enumerate()
            .map(|(i, x)| 5e-5 * x + if i % 2 == 0 { 0.01 } else { -0.01 })
            .collect();
        let f2 = fit_line(&a, &d2, None).unwrap();
        let c2 = collective_k(&f2, &law, 20.0, sc, 0.95).unwrap();
        assert!(c2.k.is_some() && c2.ci_hi.is_none() && c2.upper_unbounded && c2.ci().is_none());
        assert!(c2.ci_lo.unwrap() < c2.k.unwrap());
        // Falling D(A): no K, but a lower bound when the upper slope bound is > 0.
        let d3: Vec<f64> = a
            .iter()
            .enumerate()
            .map(|(i, x)| -1e-6 * x + if i % 2 == 0 { 0.01 } else { -0.01 })
            .collect();
        let c3 = collective_k(&fit_line(&a, &d3, None).unwrap(), &law, 20.0, sc, 0.95).unwrap();
        assert!(c3.k.is_none() && c3.upper_unbounded && c3.ci_lo.is_some());
        // Two points: K, no interval.
        let c4 = collective_k(
            &fit_line(&[60.0, 200.0], &[0.004, 0.02], None).unwrap(),
            &law,
            20.0,
            sc,
            0.95,
        )
        .unwrap();
        assert!(c4.k.is_some() && c4.no_interval && c4.ci_lo.is_none() && c4.ci_hi.is_none());
        // Invalid arguments.
        assert!(collective_k(&f, &law, 20.0, sc, 1.0).is_err());
        assert!(collective_k(&f, &law, 0.0, sc, 0.95).is_err());
        assert!(collective_k(&f, &law, 20.0, f64::NAN, 0.95).is_err());
    }

    /// Exact medians of the same data (sorted), odd and even counts, and quantiles.
    #[test]
    fn histogram_median_against_exact() {
        let mut g = Rng::new(21);
        for n in [1usize, 2, 3, 10, 101, 1000, 20_001] {
            let mut h = HistogramMedian::for_ln_k();
            let mut x: Vec<f64> = (0..n).map(|_| 0.19f64.ln() + 0.45 * g.normal()).collect();
            for &v in &x {
                h.update(v);
            }
            x.sort_by(f64::total_cmp);
            let exact = if n % 2 == 1 {
                x[n / 2]
            } else {
                0.5 * (x[n / 2 - 1] + x[n / 2])
            };
            let half_gap = if n % 2 == 1 {
                0.0
            } else {
                0.5 * (x[n / 2] - x[n / 2 - 1])
            };
            let m = h.median().unwrap();
            assert!(!m.clipped);
            assert!(
                (m.value - exact).abs() <= h.bin_width() + half_gap + 1e-12,
                "n {n}: {} vs {exact}",
                m.value
            );
            for q in [0.1, 0.9] {
                let r = (q * (n - 1) as f64).floor() as usize;
                assert!((h.quantile(q).unwrap().value - x[r]).abs() <= h.bin_width() + 1e-12);
            }
        }
        let mut h = HistogramMedian::new(0.0, 1.0, 0.1).unwrap();
        assert_eq!(h.median(), None);
        for v in [-5.0, -4.0, -3.0, 0.55, f64::NAN] {
            h.update(v);
        }
        assert_eq!(
            h.median(),
            Some(HistQuantile {
                value: 0.0,
                clipped: true
            })
        );
        assert_eq!((h.count(), h.rejected()), (4, 1));
        assert!(
            HistogramMedian::new(1.0, 0.0, 0.1).is_err()
                && HistogramMedian::new(0.0, 1.0, 0.0).is_err()
                && HistogramMedian::new(0.0, 1e9, 1e-3).is_err()
        );
    }
}
