//! The scaled forward step of banded models: no backward transition and no forward jump beyond the band
//! (`a_ij = 0` unless `0 <= j - i <= band`), the left-to-right chains the learner fits. Each frame visits
//! only the `band + 1` transitions into each state.
//!
//! A left-to-right chain cannot give a state back the share f32 lost: once the chain has moved on, the
//! states behind it decay without bound, and data that later favours them needs exactly those shares (the
//! dense step's argument, that every state is reached again from the leading ones, fails here). So a
//! state whose share falls below e^-40 keeps it as its ln (bit `j` of `Forward::log_states`): those states
//! are updated in the log domain (`ln sum_i exp(ln alpha_i + ln a_ij)`, a term more than 24 nats below
//! the largest skipped), the others stay linear (`sum_i alpha_i a_ij`, times `exp(log b_j - m)`), and a
//! state moves between the two forms as its share crosses e^-40 (back above e^-36). The scale `c_t` sums
//! the linear states only; the ln-kept ones are below e^-30 of it each, or the frame is done again wholly
//! in the log domain ([`log_step`]), as are the first frame and a frame with no linear product left.

use crate::arrays::{Arrays, Scratch};
use crate::forward::{log_step, Forward, ZERO_TRANSITION_LOG};
use crate::kernels::log_densities;
use crate::math::{exp, ln};

/// The band of a model with a backward transition.
pub const DENSE: u8 = 255;
/// Transitions below this go through the ln of the share (a linear product could underflow).
pub(crate) const MIN_LINEAR_TRANSITION: f32 = 1e-10;

/// A share below e^-40 is kept as its ln.
const LN_TINY: f32 = -40.0;
/// A share kept as its ln goes back to the linear form above e^-36.
const LN_BACK: f32 = -36.0;
/// Every ln-kept state must be this far below the scale `c_t`, which leaves them out.
pub(crate) const LN_LEFT_OUT: f32 = -30.0;
/// A linear product below this (before the division by `c_t`) is kept as its ln instead.
const MIN_PRODUCT: f32 = 1e-30;
/// An ln-kept input below this is negligible next to linear inputs of at least `MIN_PRODUCT` (1.6e-8).
pub(crate) const LN_NEGLIGIBLE_INPUT: f32 = -87.0;
/// A term this far below the largest adds less than 4e-11 to a sum: its `exp` is skipped.
pub(crate) const LN_SKIP: f32 = 24.0;

/// The largest forward jump of a non-zero transition, or [`DENSE`] when a transition goes backward.
pub(crate) fn band_of(n: usize, log_trans: impl Fn(usize) -> f32) -> u8 {
    let mut band = 0;
    for i in 0..n {
        for j in 0..n {
            if log_trans(i * n + j) > ZERO_TRANSITION_LOG {
                if j < i {
                    return DENSE;
                }
                band = band.max(j - i);
            }
        }
    }
    band as u8
}

/// One frame of a banded model (`band` < `a.n`), `first` for the demonstration's first frame.
#[inline(always)]
pub(crate) fn banded_step(
    a: &Arrays<'_>,
    band: usize,
    f: &mut Forward,
    x: &[f32],
    first: bool,
    scratch: &mut Scratch,
) {
    if first || !scaled(a, band, f, x, scratch) {
        exact_frame(a, f, x, first);
    }
}

/// The frame wholly in the log domain, then each state back in the form its share calls for.
#[inline(never)]
pub(crate) fn exact_frame(a: &Arrays<'_>, f: &mut Forward, x: &[f32], first: bool) {
    let n = a.n;
    if !first {
        for (j, al) in f.alpha.iter_mut().enumerate().take(n) {
            let bit = 1 << j;
            if f.linear_states & bit != 0 {
                *al = ln(*al);
            } else if f.log_states & bit == 0 {
                *al = f32::NEG_INFINITY;
            }
        }
    }
    log_step(a, f, x, first);
    settle(f, n);
}

/// Puts each of the first `n` states, `alpha` holding ln shares that sum to 1, in the form its share
/// calls for: linear from e^-40, ln below, 0 below e^-5000 (what a table's LOG_ZERO makes, a zero).
pub(crate) fn settle(f: &mut Forward, n: usize) {
    let (mut linear, mut logs) = (0u16, 0u16);
    for (j, al) in f.alpha.iter_mut().enumerate().take(n) {
        if *al >= LN_TINY {
            *al = exp(*al);
            linear |= 1 << j;
        } else if *al > ZERO_TRANSITION_LOG {
            logs |= 1 << j;
        } else {
            *al = 0.0;
        }
    }
    f.linear_states = linear;
    f.log_states = logs;
}

/// ln of the sum of `exp` of the terms `push`ed, skipping those more than [`LN_SKIP`] below the largest.
pub(crate) struct LogSum {
    max: f32,
    /// sum of exp(term - max)
    sum: f32,
}

impl LogSum {
    /// No term yet.
    pub(crate) const EMPTY: Self = Self {
        max: f32::NEG_INFINITY,
        sum: 0.0,
    };

    #[inline(always)]
    pub(crate) fn push(&mut self, t: f32) {
        if self.max == f32::NEG_INFINITY {
            (self.max, self.sum) = (t, 1.0);
        } else if t > self.max {
            let z = self.max - t;
            self.sum = if z > -LN_SKIP {
                self.sum * exp(z) + 1.0
            } else {
                1.0
            };
            self.max = t;
        } else {
            let z = t - self.max;
            if z > -LN_SKIP {
                self.sum += exp(z);
            }
        }
    }

    /// The ln of the sum; `-inf` for no term.
    #[inline(always)]
    pub(crate) fn value(&self) -> f32 {
        if self.sum == 1.0 {
            self.max
        } else {
            self.max + ln(self.sum)
        }
    }
}

/// The scaled frame; false (nothing changed) when it cannot be done exactly, see the module docs.
#[inline(always)]
fn scaled(a: &Arrays<'_>, band: usize, f: &mut Forward, x: &[f32], s: &mut Scratch) -> bool {
    let n = a.n;
    let Scratch { dens, next } = s;
    let _ = log_densities::<true>(a, x, dens, n);
    // Normalise by the best density among the states a linear share flows into.
    let mut reach = f.linear_states;
    for _ in 0..band {
        reach |= reach << 1;
    }
    let mut top = f32::NEG_INFINITY;
    for (j, &d) in dens.iter().enumerate().take(n) {
        if (reach >> j) & 1 != 0 && d > top {
            top = d;
        }
    }
    if top == f32::NEG_INFINITY {
        return false;
    }
    let (linear, logs) = (f.linear_states, f.log_states);
    let (mut new_linear, mut new_logs) = (0u16, 0u16);
    let mut c = 0.0;
    let mut tail = f32::NEG_INFINITY;
    for j in 0..n {
        let bit = 1u16 << j;
        let mut lin = 0.0f32;
        let mut kept = LogSum::EMPTY;
        for i in j.saturating_sub(band)..=j {
            let (from, k) = (1u16 << i, i * n + j);
            if linear & from != 0 {
                let t = a.trans[k];
                if t >= MIN_LINEAR_TRANSITION {
                    lin += f.alpha[i] * t;
                } else if a.log_trans[k] > ZERO_TRANSITION_LOG {
                    // Too small for a linear product (a learner can fit e^-147): through the ln.
                    kept.push(ln(f.alpha[i]) + a.log_trans[k]);
                }
            } else if logs & from != 0 {
                kept.push(f.alpha[i] + a.log_trans[k]);
            }
        }
        let z = dens[j] - top;
        let mut log_value = None;
        if kept.max > f32::NEG_INFINITY {
            let l_in = kept.value();
            if lin == 0.0 {
                log_value = Some(l_in + z);
            } else if l_in >= LN_NEGLIGIBLE_INPUT {
                lin += exp(l_in);
            } else if lin < MIN_PRODUCT {
                let l_lin = ln(lin);
                let (hi, lo) = if l_lin > l_in {
                    (l_lin, l_in)
                } else {
                    (l_in, l_lin)
                };
                log_value = Some(hi + ln(1.0 + exp(lo - hi)) + z);
            }
        }
        if log_value.is_none() && lin > 0.0 {
            let p = if z >= LN_NEGLIGIBLE_INPUT {
                lin * exp(z)
            } else {
                0.0
            };
            if p >= MIN_PRODUCT {
                next[j] = p;
                c += p;
                new_linear |= bit;
                continue;
            }
            log_value = Some(ln(lin) + z);
        }
        match log_value {
            Some(l) if l > ZERO_TRANSITION_LOG => {
                next[j] = l;
                new_logs |= bit;
                if l > tail {
                    tail = l;
                }
            }
            _ => next[j] = 0.0,
        }
    }
    if c.is_nan() || c <= 0.0 {
        return false;
    }
    let ln_c = ln(c);
    if tail - ln_c > LN_LEFT_OUT {
        return false;
    }
    let inv = 1.0 / c;
    for (j, (al, &v)) in f.alpha.iter_mut().zip(next.iter()).enumerate().take(n) {
        let bit = 1u16 << j;
        if new_linear & bit != 0 {
            let share = v * inv;
            // e^-40
            if share >= 4.248_354e-18 {
                *al = share;
            } else {
                *al = ln(share);
                (new_linear, new_logs) = (new_linear & !bit, new_logs | bit);
            }
        } else if new_logs & bit != 0 {
            let l = v - ln_c;
            if l > LN_BACK {
                *al = exp(l);
                (new_linear, new_logs) = (new_linear | bit, new_logs & !bit);
            } else {
                *al = l;
            }
        } else {
            *al = 0.0;
        }
    }
    f.linear_states = new_linear;
    f.log_states = new_logs;
    f.log_likelihood += ln_c + top;
    true
}
