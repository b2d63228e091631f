//! An exponential the E-steps can inline and the compiler can vectorise.
//!
//! The deconvolved mixture's E-step spends most of its time in `exp`: about 16 per
//! event and component (a Newton step, five node factors, ten node weights). libm's
//! `exp` is a call per value that the compiler cannot vectorise; this one is a few
//! dozen branch-free floating-point operations, so a loop over a rule's nodes runs two
//! (SSE2) or four (AVX) lanes at a time.
//!
//! # Method
//! Cody–Waite reduction `x = n·ln 2 + r`, |r| ≤ ln 2 / 2, with n rounded by the
//! 1.5·2⁵² trick (no rounding instruction, which SSE2 lacks) and ln 2 split in two so
//! that `n·LN2_HI` is exact; `eʳ` by its Taylor polynomial to degree 13 (truncation
//! below 4·10⁻¹⁸ relative), evaluated by Estrin's scheme; the result scaled by
//! 2·2ⁿ⁻¹, built from its exponent bits. Everything is lane-wise arithmetic and
//! selects (no table, no branch, no 64-bit arithmetic shift, which AVX2 lacks), so
//! the compiler vectorises a loop of it. Relative error against libm: ≤ 1e-15
//! (test `matches_libm`); exact at 0.
//!
//! # Range
//! Results below 3.3·10⁻³⁰⁸ (x < −708) are flushed to 0 — an E-step's weights are
//! relative to the largest one, so such a weight is nothing anyway; x > 709.78 gives
//! +∞ as eˣ does; NaN gives NaN.

/// Above this, eˣ overflows to +∞.
const MAX_X: f64 = 709.782_712_893_384;
/// Below this the result is flushed to 0 (eˣ < 3.3·10⁻³⁰⁸; the scaling needs n ≥ −1021).
const MIN_X: f64 = -708.0;
const LOG2_E: f64 = std::f64::consts::LOG2_E;
/// ln 2 = LN2_HI + LN2_LO, LN2_HI with 21 trailing zero bits, so n·LN2_HI is exact
/// for |n| < 2²¹ (fdlibm's split).
const LN2_HI: f64 = f64::from_bits(0x3FE6_2E42_FEE0_0000);
const LN2_LO: f64 = f64::from_bits(0x3DEA_39EF_3579_3C76);
/// 1.5·2⁵²: adding it rounds a value of magnitude < 2⁵¹ to an integer n, and the sum's
/// bits minus this constant's are n.
const SHIFT: f64 = 6_755_399_441_055_744.0;

/// 1/k! for k = 0..=13.
const INV_FACT: [f64; 14] = [
    1.0,
    1.0,
    0.5,
    1.0 / 6.0,
    1.0 / 24.0,
    1.0 / 120.0,
    1.0 / 720.0,
    1.0 / 5040.0,
    1.0 / 40320.0,
    1.0 / 362_880.0,
    1.0 / 3_628_800.0,
    1.0 / 39_916_800.0,
    1.0 / 479_001_600.0,
    1.0 / 6_227_020_800.0,
];

/// eˣ (see the module docs for the range: 0 below x = −708).
#[inline(always)]
pub fn exp(x: f64) -> f64 {
    let xc = x.clamp(MIN_X, MAX_X);
    let t = xc * LOG2_E + SHIFT;
    let nf = t - SHIFT;
    // n ∈ [−1021, 1024], as the two's-complement difference of the bit patterns.
    let n = t.to_bits().wrapping_sub(SHIFT.to_bits());
    let r = (xc - nf * LN2_HI) - nf * LN2_LO;
    // Estrin: pairs, then pairs of pairs.
    let r2 = r * r;
    let r4 = r2 * r2;
    let r8 = r4 * r4;
    let c = &INV_FACT;
    let p01 = c[0] + c[1] * r;
    let p23 = c[2] + c[3] * r;
    let p45 = c[4] + c[5] * r;
    let p67 = c[6] + c[7] * r;
    let p89 = c[8] + c[9] * r;
    let p1011 = c[10] + c[11] * r;
    let p1213 = c[12] + c[13] * r;
    let q0 = p01 + p23 * r2;
    let q1 = p45 + p67 * r2;
    let q2 = p89 + p1011 * r2;
    let p = (q0 + q1 * r4) + (q2 + p1213 * r4) * r8;
    // 2ⁿ⁻¹ is a normal number for n ≥ −1021 and finite for n ≤ 1024; 2·p ∈ [1.4, 2.9].
    let s = f64::from_bits(n.wrapping_add(1022) << 52);
    let y = (p * 2.0) * s;
    let y = if x < MIN_X { 0.0 } else { y };
    let y = if x > MAX_X { f64::INFINITY } else { y };
    if x.is_nan() {
        x
    } else {
        y
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;
    use proptest::prelude::*;

    fn rel(a: f64, b: f64) -> f64 {
        if a == b {
            0.0
        } else {
            ((a - b) / b).abs()
        }
    }

    #[test]
    fn matches_libm() {
        // Uniform over the whole range and dense near 0, where the E-steps live.
        let mut rng = Rng::new(7);
        let mut worst: f64 = 0.0;
        for i in 0..400_000 {
            let x = if i % 2 == 0 {
                MIN_X + (MAX_X - MIN_X) * rng.uniform()
            } else {
                40.0 * (rng.uniform() - 0.5)
            };
            let (a, b) = (exp(x), x.exp());
            if x >= MIN_X {
                worst = worst.max(rel(a, b));
            } else {
                assert_eq!(a, 0.0, "x {x}: flushed to 0");
            }
        }
        assert!(worst <= 1e-15, "worst relative error {worst:e}");
    }

    #[test]
    fn ln2_split() {
        // LN2_HI has 21 trailing zero bits (n·LN2_HI is exact for |n| < 2²¹; here
        // |n| ≤ 1024) and the two add up to ln 2 …
        assert_eq!(LN2_HI.to_bits() & 0x1F_FFFF, 0);
        assert_eq!(LN2_HI + LN2_LO, std::f64::consts::LN_2);
        // … and LN2_LO is the rest of ln 2 beyond f64's (ln 2 − LN_2 is below half
        // an ulp of LN_2, 5.6e-17).
        assert!(((std::f64::consts::LN_2 - LN2_HI) - LN2_LO).abs() < 5.6e-17);
    }

    #[test]
    fn special_values() {
        assert_eq!(exp(0.0), 1.0);
        assert_eq!(exp(f64::NEG_INFINITY), 0.0);
        assert_eq!(exp(-746.0), 0.0);
        assert_eq!(exp(-708.1), 0.0);
        assert!((exp(-708.0) - (-708.0f64).exp()).abs() / (-708.0f64).exp() <= 1e-15);
        assert!((exp(MAX_X) - MAX_X.exp()).abs() / MAX_X.exp() <= 1e-15);
        assert_eq!(exp(710.0), f64::INFINITY);
        assert_eq!(exp(f64::INFINITY), f64::INFINITY);
        assert!(exp(f64::NAN).is_nan());
        assert!((exp(1.0) - std::f64::consts::E).abs() <= f64::EPSILON * 3.0);
        assert!((exp(709.7) - 709.7f64.exp()).abs() / 709.7f64.exp() <= 1e-15);
    }

    proptest! {
        /// eᵃ·eᵇ = eᵃ⁺ᵇ to rounding, and monotone: an identity libm is not needed for.
        #[test]
        fn functional_equation(a in -300.0f64..300.0, b in -300.0f64..300.0) {
            let (l, r) = (exp(a) * exp(b), exp(a + b));
            // a + b itself rounds: its error δ gives a relative change δ in eᵃ⁺ᵇ.
            let slack = 4e-15 + (a + b).abs() * f64::EPSILON;
            prop_assert!(rel(l, r) <= slack, "{l:e} vs {r:e}");
            if a < b {
                prop_assert!(exp(a) <= exp(b));
            }
        }
    }
}
