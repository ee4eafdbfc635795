//! `ln(e^a + e^b)` without `exp` or `ln`: `a + softplus(b - a)` with `softplus(d) = ln(1 + e^d)` read from
//! a table of cubics (written by `build.rs`: 128 intervals of 1/4 over [-16, 16), 2 KiB of flash), about
//! 14 M4 instructions. Beyond 16 nats apart the smaller term adds less than 1.2e-7: the larger is the sum.
//!
//! Error: the cubics are within 1.6e-7 of `softplus` (Chebyshev interpolation, see `build.rs`), and the
//! evaluation in f32 adds a few ulp of the result. The log-sum-exp of a forward step is 1-Lipschitz in
//! every term, so a chain's log-likelihood after `T` frames is off by at most `T` times the error of one
//! frame's sums (`B` per state for band `B`): `tests/math.rs` measures the per-call error and
//! `tests/scorer.rs` the whole against the f64 reference over long demonstrations.

include!(concat!(env!("OUT_DIR"), "/softplus.rs"));

/// The ln of an impossible value (an unreached state, a zero transition): so far below every real one
/// that it never counts in a sum, yet finite, so that sums of it stay finite and differences of it are
/// not NaN. A real value is within a few `MAX_QUADRATIC` of the largest (the chain step shifts its
/// values every few frames), 1e7 times closer.
pub const DEAD: f32 = -1e37;
/// Below this a chain's largest value means no path at all.
pub(crate) const NO_PATH: f32 = -1e36;

/// Intervals per nat, and the table's offset: `d` maps to `t = d * 4 + 64`, interval `trunc(t)`.
const PER_UNIT: f32 = 4.0;
const OFFSET: f32 = 64.0;

/// `ln(e^a + e^b)` for finite terms (the chain step writes an impossible value as [`DEAD`], not `-inf`:
/// two `-inf` would make a NaN).
#[inline(always)]
pub fn log_add(a: f32, b: f32) -> f32 {
    log_add_in(&SOFTPLUS, a, b)
}

/// The table, for [`log_add_in`].
pub(crate) type Softplus = [[f32; 4]; 128];

/// The table as an opaque pointer, for a loop of [`log_add_in`]: the compiler then keeps it in a
/// register instead of building its address again for every call (two instructions each).
#[inline(always)]
pub(crate) fn softplus_table() -> &'static Softplus {
    core::hint::black_box(&SOFTPLUS)
}

/// [`log_add`] with the table given.
#[inline(always)]
pub(crate) fn log_add_in(table: &Softplus, a: f32, b: f32) -> f32 {
    let d = (b - a) * PER_UNIT;
    let t = d + OFFSET;
    // Saturating (vcvt): `d` below -16.25 gives a negative index, above 16 one past the table. Between
    // -16.25 and -16 (`t` in (-1, 0), truncated to 0) the first cubic extrapolates a term below 1.2e-7.
    let i = t as i32;
    match table.get(i as usize) {
        Some(c) => {
            // Not `t - i`: `t` has lost the low bits of `d` (an ulp of 64 is 7.6e-6); `d - (i - 64)` is exact.
            let u = d - (i as f32 - OFFSET);
            a + (((c[3] * u + c[2]) * u + c[1]) * u + c[0])
        }
        None if d > 0.0 => b,
        None => a,
    }
}
