//! exp and ln for the scorer. `libm` (a port of musl) is accurate to about one ulp; micromath's `ln` is off
//! by up to 0.12 below 1, which would bias every log-likelihood. `tests/math.rs` measures both.

/// e^x in f32.
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    libm::expf(x)
}

/// Natural log in f32.
#[inline(always)]
pub fn ln(x: f32) -> f32 {
    libm::logf(x)
}
