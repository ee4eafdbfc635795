//! exp and ln for the scorer, inlined where it runs them (per state and frame). Written by hand because the
//! crates do not fit: `libm` (musl) is accurate but a call costs about 58 (`expf`) and 50 (`logf`) M4
//! instructions, most of it argument checks the scorer does not need; micromath's `ln` is off by up to
//! 0.12 below 1, which would bias every log-likelihood. `tests/math.rs` measures all three.
//!
//! `exp` is Cephes' `expf` reduction (round `x / ln 2` to `n`, the remainder `r` in two steps) with a
//! degree-5 minimax polynomial for `e^r` and `n` added to the exponent bits: within 3e-7 of `e^x`
//! relative, about 16 instructions. `ln` is musl's `logf` without its
//! call and checks (same polynomial, same result to an ulp): about 25.

/// `exp(x)` is exactly 0 for every `x` below this (as `expf`: it underflows past the smallest subnormal).
pub(crate) const EXP_ZERO_BELOW: f32 = -104.0;

const LOG2E: f32 = core::f32::consts::LOG2_E;
/// `ln 2` split so that `n * LN2_HI` is exact for the `n` that occur.
const EXP_LN2_HI: f32 = 0.693_359_4;
const EXP_LN2_LO: f32 = -2.121_944_4e-4;
/// 1.5 * 2^23: adding it rounds to an integer held in the low mantissa bits.
const ROUND: f32 = 12_582_912.0;

/// `exp(x)` is a normal f32 from here up to 88.
pub(crate) const EXP_NORMAL_FROM: f32 = -87.0;

/// e^x in f32 (relative error below 3e-7; 0 below -104, NaN for NaN).
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    if x >= EXP_NORMAL_FROM {
        exp_normal(if x > 88.0 { 88.0 } else { x })
    } else {
        exp_tiny(x)
    }
}

/// e^x for x in [-87, 88], where the result is a normal f32 (the caller knows x is there).
#[inline(always)]
pub(crate) fn exp_normal(x: f32) -> f32 {
    let (p, n) = reduce(x);
    f32::from_bits((p.to_bits() as i32).wrapping_add(n << 23) as u32)
}

/// `e^x = p 2^n` with `p` in [0.7, 1.42].
#[inline(always)]
fn reduce(x: f32) -> (f32, i32) {
    let t = x * LOG2E + ROUND;
    let n = (t.to_bits() as i32).wrapping_sub(ROUND.to_bits() as i32);
    let k = t - ROUND;
    let r = (x - k * EXP_LN2_HI) - k * EXP_LN2_LO;
    // Minimax for e^r on [-ln 2 / 2, ln 2 / 2] with the constant term 1 (2.4e-7 relative in f32).
    let p = ((((8.297_655e-3 * r + 4.191_538_3e-2) * r + 1.666_757_5e-1) * r + 4.999_889_4e-1) * r
        + 9.999_997e-1)
        * r
        + 1.0;
    (p, n)
}

/// e^x below -87: subnormal results (built as a normal `p 2^(n+25)`, then one rounding by 2^-25), 0
/// below -104, NaN for NaN.
#[cold]
#[inline(never)]
fn exp_tiny(x: f32) -> f32 {
    if x >= EXP_ZERO_BELOW {
        let (p, n) = reduce(x);
        f32::from_bits((p.to_bits() as i32).wrapping_add((n + 25) << 23) as u32)
            * (1.0 / 33_554_432.0)
    } else if x.is_nan() {
        x
    } else {
        0.0
    }
}

const LN2_HI: f32 = 6.931_381e-1;
const LN2_LO: f32 = 9.058_001e-6;
const LG1: f32 = 0.666_666_6;
const LG2: f32 = 0.400_009_72;
const LG3: f32 = 0.284_987_87;
const LG4: f32 = 0.242_790_79;

/// Natural log in f32 (musl's `logf`: within an ulp; -inf for 0, NaN below 0).
#[inline(always)]
pub fn ln(x: f32) -> f32 {
    let bits = x.to_bits();
    if !(0x0080_0000..0x7f80_0000).contains(&bits) {
        return ln_special(x);
    }
    // x = 2^k (1 + f) with 1 + f in [sqrt(2)/2, sqrt(2)).
    let shifted = bits.wrapping_add(0x3f80_0000 - 0x3f35_04f3);
    let k = ((shifted >> 23) as i32 - 0x7f) as f32;
    let f = f32::from_bits((shifted & 0x007f_ffff) + 0x3f35_04f3) - 1.0;
    let s = f / (2.0 + f);
    let z = s * s;
    let w = z * z;
    let r = z * (LG1 + w * LG3) + w * (LG2 + w * LG4);
    let hfsq = 0.5 * f * f;
    s * (hfsq + r) + k * LN2_LO - hfsq + f + k * LN2_HI
}

/// ln of 0, subnormals, negatives, infinities and NaN.
#[cold]
#[inline(never)]
fn ln_special(x: f32) -> f32 {
    if x == 0.0 {
        f32::NEG_INFINITY
    } else if x.is_nan() || x < 0.0 {
        f32::NAN
    } else if x.is_infinite() {
        x
    } else {
        // Subnormal: scale into the normal range first.
        ln(x * 33_554_432.0) - 25.0 * core::f32::consts::LN_2
    }
}
