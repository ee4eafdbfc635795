//! The numeric kernels of the forward step: Gaussian log-densities, the transition product, max and
//! log-sum-exp, written so that the M4 build keeps accumulators in FPU registers and avoids libm calls
//! where the result is exact anyway.

use marionette_protocol::table::MAX_STATES;

use crate::arrays::Arrays;
use crate::math::{exp, ln, EXP_ZERO_BELOW};

/// Largest quadratic form used; keeps log-densities finite for huge (finite) features.
pub(crate) const MAX_QUADRATIC: f32 = 1e30;

/// `log b_j(x)` for the first `m` states into `out[..m]`, for a dimension known at compile time (so the
/// quadratic form is unrolled; see [`log_densities`]); returns the largest and the sum of the quadratic
/// forms (NaN or above `MAX_QUADRATIC` when one of them is).
#[inline(always)]
fn log_densities_d<const D: usize, const CLAMP: bool>(
    a: &Arrays<'_>,
    x: &[f32],
    out: &mut [f32; MAX_STATES],
    m: usize,
) -> (f32, f32) {
    let mut top = f32::NEG_INFINITY;
    let mut q_sum = 0.0f32;
    let p = D * (D + 1) / 2;
    let mut xd = [0f32; D];
    for (v, &xk) in xd.iter_mut().zip(x) {
        *v = xk;
    }
    for ((o, mu), (u, &ln)) in out
        .iter_mut()
        .zip(a.means.chunks_exact(D))
        .zip(a.chol.chunks_exact(p).zip(a.log_norm))
        .take(m)
    {
        let mut diff = [0f32; D];
        for ((dk, &mk), &xk) in diff.iter_mut().zip(mu).zip(&xd) {
            *dk = xk - mk;
        }
        // Sums start from their first product, not from 0.0 (`0.0 + p` is an add the compiler keeps).
        let mut q = 0.0;
        let mut at = 0;
        for r in 0..D {
            let mut z = u[at] * diff[0];
            for c in 1..=r {
                z += u[at + c] * diff[c];
            }
            at += r + 1;
            q = if r == 0 { z * z } else { q + z * z };
        }
        // Also catches NaN (0 * inf when a huge feature overflows).
        if CLAMP && (q.is_nan() || q > MAX_QUADRATIC) {
            q = MAX_QUADRATIC;
        }
        q_sum += q;
        *o = ln - 0.5 * q;
        if *o > top {
            top = *o;
        }
    }
    (top, q_sum)
}

/// [`log_densities_d`] for the model's dimension.
#[inline(always)]
fn log_densities_of<const CLAMP: bool>(
    a: &Arrays<'_>,
    x: &[f32],
    out: &mut [f32; MAX_STATES],
    m: usize,
) -> (f32, f32) {
    match a.d {
        1 => log_densities_d::<1, CLAMP>(a, x, out, m),
        2 => log_densities_d::<2, CLAMP>(a, x, out, m),
        3 => log_densities_d::<3, CLAMP>(a, x, out, m),
        _ => log_densities_d::<4, CLAMP>(a, x, out, m),
    }
}

/// The densities again with every quadratic form clamped (huge or NaN ones are rare: out of line).
#[cold]
#[inline(never)]
fn log_densities_clamped(a: &Arrays<'_>, x: &[f32], out: &mut [f32; MAX_STATES], m: usize) -> f32 {
    log_densities_of::<true>(a, x, out, m).0
}

/// `log b_j(x) = log_norm_j - 0.5 ||U_j (x - mu_j)||^2` for the first `m` states into `out[..m]`, and
/// the largest (`-inf` for none). `CLAMP` keeps every value finite for finite input (a quadratic form is
/// at most `MAX_QUADRATIC`); without it a NaN or infinite density makes the dense step's `c_t` NaN or 0,
/// which sends the frame to its clamped slow path.
#[inline(always)]
pub(crate) fn log_densities<const CLAMP: bool>(
    a: &Arrays<'_>,
    x: &[f32],
    out: &mut [f32; MAX_STATES],
    m: usize,
) -> f32 {
    let (top, q_sum) = log_densities_of::<false>(a, x, out, m);
    // One test per frame instead of one per state: the sum is NaN or above the bound when a form is.
    if CLAMP && (q_sum.is_nan() || q_sum > MAX_QUADRATIC) {
        return log_densities_clamped(a, x, out, m);
    }
    top
}

/// `next_j = sum_i alpha_i a_ij` for `N` states known at compile time: the accumulators stay in FPU
/// registers and each term costs a load and a multiply-add.
#[inline(always)]
pub(crate) fn predict_n<const N: usize>(
    alpha: &[f32; MAX_STATES],
    trans: &[f32],
    next: &mut [f32; MAX_STATES],
) {
    let mut acc = [0f32; N];
    for (row, &ai) in trans.chunks_exact(N).zip(alpha.iter()) {
        for (s, &t) in acc.iter_mut().zip(row) {
            *s += ai * t;
        }
    }
    for (v, s) in next.iter_mut().zip(acc) {
        *v = s;
    }
}

/// [`predict_n`] for the model's number of states.
pub(crate) fn predict(
    n: usize,
    alpha: &[f32; MAX_STATES],
    trans: &[f32],
    next: &mut [f32; MAX_STATES],
) {
    macro_rules! by_states {
        ($($n:literal)*) => {
            match n {
                $($n => predict_n::<$n>(alpha, trans, next),)*
                _ => {}
            }
        };
    }
    by_states!(1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16);
}

/// ln(sum exp(v)) of finite-or-minus-infinity values; `-inf` when all are. The largest term contributes
/// exactly 1 and terms more than 104 below it exactly 0 (as `exp` would), so a column with one live term
/// costs no `exp` and no `ln`.
pub(crate) fn log_sum_exp(v: &[f32]) -> f32 {
    let mut m = f32::NEG_INFINITY;
    let mut at = 0;
    for (k, &x) in v.iter().enumerate() {
        if x > m {
            m = x;
            at = k;
        }
    }
    if m == f32::NEG_INFINITY {
        return m;
    }
    let mut s = 1.0;
    for (k, &x) in v.iter().enumerate() {
        let z = x - m;
        if k != at && z > EXP_ZERO_BELOW {
            s += exp(z);
        }
    }
    if s == 1.0 {
        m
    } else {
        m + ln(s)
    }
}
