//! The scaled step of chains: banded models of band 1 or 2 (the learner's left-to-right models). The hot
//! path of real sessions,
//! so it does what [`crate::banded`] does per state with less work per frame:
//!
//! - The division by the scale is deferred. Linear states hold `v_j = share_j * C` with `C` the sum of the
//!   linear `v_j`, ln-kept states hold `ln v_j` on the same scale, and `Forward::ln_scale` is `ln C`; the
//!   next frame's products are `v'_j = (sum_i v_i a_ij) exp(log b_j - top)` and
//!   `log P += top + ln C' - ln C`. No normalisation pass; once `C` falls below e^-30 the values are scaled
//!   back to `C = 1` (one pass every few dozen frames).
//! - States are updated in place, the last first (a state's inputs are itself and the `band` before it),
//!   and only the states that can be non-zero after the frame are visited (densities included).
//! - A state with only linear inputs costs `band + 1` multiply-adds and one `exp`; one with only ln-kept
//!   inputs a log-sum-exp of `band + 1` terms (no `exp` when they are 24 nats apart); the boundary of the
//!   two (one linear input, one ln-kept) is inline for band 1, out of line otherwise.
//! - A linear value below `MIN_VALUE` is kept as its ln, so every linear product of the next frame is a
//!   normal f32 (`MIN_VALUE * MIN_LINEAR_TRANSITION` > 1.2e-38); an ln-kept one above e^-58 is linear
//!   again.
//! - Every value is exact in either form; a frame whose result the scale cannot describe (no linear value
//!   left, or an ln-kept state not e^-30 below `C`) is renormalised in the log domain from the values just
//!   computed, as [`crate::banded`] does.

use marionette_protocol::table::MAX_STATES;

use crate::arrays::{Arrays, Scratch};
use crate::banded::{
    exact_frame, settle, LogSum, LN_LEFT_OUT, LN_NEGLIGIBLE_INPUT, LN_SKIP, MIN_LINEAR_TRANSITION,
};
use crate::forward::{Forward, ZERO_TRANSITION_LOG};
use crate::kernels::{log_densities, log_sum_exp, MAX_QUADRATIC};
use crate::math::{exp, exp_normal, ln, EXP_NORMAL_FROM};

/// A linear value below this is kept as its ln: the next frame's products stay normal f32.
const MIN_VALUE: f32 = 1e-27;
/// An ln-kept value above this (e^-58, 6.5e-26 > `MIN_VALUE`) goes back to the linear form.
const LN_BACK: f32 = -58.0;
/// Below this `ln C` the values are scaled back to `C = 1`.
const LN_RESCALE: f32 = -30.0;

/// True when a transition of the band is tiny: not 0 but below `MIN_LINEAR_TRANSITION` (`at(k)` is
/// `(ln a_k, a_k)`, row-major), so that the chain step must check its linear products (a learner can fit
/// e^-147).
pub(crate) fn has_tiny(n: usize, band: u8, at: impl Fn(usize) -> (f32, f32)) -> bool {
    let band = band as usize;
    (0..n).any(|i| {
        (i..n.min(i + band + 1)).any(|j| {
            let (lt, t) = at(i * n + j);
            lt > ZERO_TRANSITION_LOG && t < MIN_LINEAR_TRANSITION
        })
    })
}

/// One frame of a chain of band `B` (`TINY` when [`has_tiny`]); `first` for the demonstration's first
/// frame. Out of line: its own registers (inlined into the scorer's loop it spills).
#[inline(never)]
pub(crate) fn chain_step<const B: usize, const TINY: bool>(
    a: &Arrays<'_>,
    f: &mut Forward,
    x: &[f32],
    first: bool,
    scratch: &mut Scratch,
) {
    let live = f.linear_states | f.log_states;
    if first || live == 0 {
        exact_frame(a, f, x, first);
        return;
    }
    let n = a.n.min(MAX_STATES);
    // The states below `m` can be non-zero after this frame.
    let m = (16 - live.leading_zeros() as usize + B).min(n);
    let dens = &mut scratch.dens;
    let top = log_densities::<true>(a, x, dens, m);
    let (linear, logs) = (f.linear_states, f.log_states);
    let (mut new_linear, mut new_logs) = (0u16, 0u16);
    let mut c = 0.0f32;
    let mut tail = f32::NEG_INFINITY;
    for j in (0..m).rev() {
        let bit = 1u16 << j;
        // Bits j - B ..= j: the states that flow into j.
        let window = (((((1u32 << (B + 1)) - 1) << j) >> B) & 0xffff) as u16;
        let z = dens[j] - top;
        let (p, l) = if logs & window == 0 && !(TINY && tiny_into::<B>(a, n, j)) {
            // Linear (or zero) inputs only.
            let mut lin = f.alpha[j] * a.trans[j * n + j];
            for k in 1..=B {
                if k <= j {
                    lin += f.alpha[j - k] * a.trans[(j - k) * n + j];
                }
            }
            if lin == 0.0 {
                f.alpha[j] = 0.0;
                continue;
            }
            product(lin, z)
        } else if linear & window == 0 {
            // ln-kept (or zero) inputs only.
            let l = if B == 1 {
                let d = j * n + j;
                let own = if logs & bit != 0 {
                    f.alpha[j] + a.log_trans[d]
                } else {
                    f32::NEG_INFINITY
                };
                let behind = if j >= 1 && logs & (bit >> 1) != 0 {
                    f.alpha[j - 1] + a.log_trans[d - n]
                } else {
                    f32::NEG_INFINITY
                };
                log_add(own, behind)
            } else {
                let mut kept = LogSum::EMPTY;
                for k in 0..=B {
                    if k <= j && logs & (1 << (j - k)) != 0 {
                        kept.push(f.alpha[j - k] + a.log_trans[(j - k) * n + j]);
                    }
                }
                kept.value()
            } + z;
            if l > LN_BACK {
                (exp(l), f32::NEG_INFINITY)
            } else {
                (0.0, l)
            }
        } else if B == 1 && !TINY {
            // One linear input and one ln-kept (the boundary between the two).
            let d = j * n + j;
            let (lin, l_in) = if linear & bit != 0 {
                (f.alpha[j] * a.trans[d], f.alpha[j - 1] + a.log_trans[d - n])
            } else {
                (f.alpha[j - 1] * a.trans[d - n], f.alpha[j] + a.log_trans[d])
            };
            boundary(lin, l_in, z)
        } else {
            mixed::<B>(a, f, n, j, z)
        };
        if p > 0.0 {
            f.alpha[j] = p;
            c += p;
            new_linear |= bit;
        } else if l > ZERO_TRANSITION_LOG {
            f.alpha[j] = l;
            new_logs |= bit;
            if l > tail {
                tail = l;
            }
        } else {
            f.alpha[j] = 0.0;
        }
    }
    f.linear_states = new_linear;
    f.log_states = new_logs;
    if c.is_nan() || c <= 0.0 {
        renormalise(f, m, top);
        return;
    }
    let ln_c = ln(c);
    if tail > ln_c + LN_LEFT_OUT {
        renormalise(f, m, top);
        return;
    }
    f.log_likelihood += top + (ln_c - f.ln_scale);
    f.ln_scale = ln_c;
    if ln_c < LN_RESCALE {
        rescale(f, m, c, ln_c);
    }
}

/// True when a transition into state `j` is tiny.
#[inline(always)]
fn tiny_into<const B: usize>(a: &Arrays<'_>, n: usize, j: usize) -> bool {
    (0..=B.min(j)).any(|k| {
        let at = (j - k) * n + j;
        a.log_trans[at] > ZERO_TRANSITION_LOG && a.trans[at] < MIN_LINEAR_TRANSITION
    })
}

/// The linear product `lin * exp(z)`, or `(0, ln lin + z)` when it is below `MIN_VALUE`.
#[inline(always)]
fn product(lin: f32, z: f32) -> (f32, f32) {
    // z <= 0; below -87 the product is below every linear value.
    let p = if z >= EXP_NORMAL_FROM {
        lin * exp_normal(z)
    } else {
        0.0
    };
    if p >= MIN_VALUE {
        (p, f32::NEG_INFINITY)
    } else {
        (0.0, ln_of(lin) + z)
    }
}

/// `ln lin`, out of line: a product below `MIN_VALUE` is rare.
#[cold]
#[inline(never)]
fn ln_of(lin: f32) -> f32 {
    ln(lin)
}

/// A state with both linear and ln-kept inputs (the boundary between the two), or with a tiny transition
/// in: its linear product, or `(0, ln value)`.
#[inline(never)]
fn mixed<const B: usize>(a: &Arrays<'_>, f: &Forward, n: usize, j: usize, z: f32) -> (f32, f32) {
    let mut lin = 0.0f32;
    let mut kept = LogSum::EMPTY;
    for k in 0..=B.min(j) {
        let (i, at) = (j - k, (j - k) * n + j);
        if f.linear_states & (1 << i) != 0 {
            if a.trans[at] >= MIN_LINEAR_TRANSITION {
                lin += f.alpha[i] * a.trans[at];
            } else if a.log_trans[at] > ZERO_TRANSITION_LOG {
                // Too small for a linear product: through the ln.
                kept.push(ln(f.alpha[i]) + a.log_trans[at]);
            }
        } else if f.log_states & (1 << i) != 0 {
            kept.push(f.alpha[i] + a.log_trans[at]);
        }
    }
    let l_in = kept.value();
    if l_in == f32::NEG_INFINITY {
        return if lin == 0.0 {
            (0.0, f32::NEG_INFINITY)
        } else {
            product(lin, z)
        };
    }
    boundary(lin, l_in, z)
}

/// A state whose inputs sum to `lin` (linear) and `e^l_in` (ln-kept): its linear product, or `(0, ln
/// value)`.
#[inline(always)]
fn boundary(lin: f32, l_in: f32, z: f32) -> (f32, f32) {
    if lin == 0.0 {
        // The linear inputs' transitions are zeros or tiny.
        return (0.0, l_in + z);
    }
    if l_in >= LN_NEGLIGIBLE_INPUT {
        product(lin + exp(l_in), z)
    } else if lin < MIN_VALUE {
        (0.0, log_add(ln(lin), l_in) + z)
    } else {
        // The ln-kept inputs are below 1.6e-11 of the linear ones: negligible.
        product(lin, z)
    }
}

/// `ln(e^a + e^b)`, skipping the smaller when it is more than `LN_SKIP` below (`-inf` for two `-inf`).
#[inline(always)]
fn log_add(a: f32, b: f32) -> f32 {
    let (hi, lo) = if a >= b { (a, b) } else { (b, a) };
    let d = lo - hi;
    if d > -LN_SKIP {
        hi + ln(1.0 + exp(d))
    } else {
        hi
    }
}

/// The frame's values (state `j` is `v_j e^(log P - ln C + top)`, linear or ln-kept by the new bits)
/// normalised in the log domain, then each state put back in the form its share calls for.
#[inline(never)]
fn renormalise(f: &mut Forward, m: usize, top: f32) {
    let mut la = [f32::NEG_INFINITY; MAX_STATES];
    for (j, (l, &v)) in la.iter_mut().zip(&f.alpha).enumerate().take(m) {
        if f.linear_states & (1 << j) != 0 {
            *l = ln(v);
        } else if f.log_states & (1 << j) != 0 {
            *l = v;
        }
    }
    let total = log_sum_exp(&la[..m]);
    if !total.is_finite() {
        // No path at all (every state's inputs impossible): a finite, very poor score, and a fresh start
        // (as the log-domain step makes).
        f.log_likelihood += -MAX_QUADRATIC;
        la[..m].iter_mut().for_each(|l| *l = 0.0);
    } else {
        f.log_likelihood += top - f.ln_scale + total;
        la[..m].iter_mut().for_each(|l| *l -= total);
    }
    f.alpha[..m].copy_from_slice(&la[..m]);
    settle(f, m);
}

/// Scales the values back to `C = 1` (`c = C`, `ln_c = ln C`).
#[cold]
#[inline(never)]
fn rescale(f: &mut Forward, m: usize, c: f32, ln_c: f32) {
    let inv = 1.0 / c;
    for (j, al) in f.alpha.iter_mut().enumerate().take(m) {
        if f.linear_states & (1 << j) != 0 {
            *al *= inv;
        } else if f.log_states & (1 << j) != 0 {
            *al -= ln_c;
        }
    }
    f.ln_scale = 0.0;
}
