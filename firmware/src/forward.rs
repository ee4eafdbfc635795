//! The forward state of one model, and the frames of dense models (every transition at least
//! `MIN_DENSE_TRANSITION`) and of models that run wholly in the log domain. Banded (left-to-right) models
//! have their own scaled step in [`crate::banded`].
//!
//! Per frame and model (the same algorithm as the host's f64 scorer):
//! `log b_j(x) = log_norm_j - 0.5 ||U_j (x - mu_j)||^2`; `m = max_j log b_j`; `b'_j = exp(log b_j - m)`;
//! `alpha_t(j) = (sum_i alpha_{t-1}(i) a_ij) b'_j` (`pi_j b'_j` at the first frame); `c_t = sum_j alpha_t(j)`;
//! `alpha_t /= c_t`; `log P += ln c_t + m`. Subtracting `m` keeps the best state's density at 1, so `c_t`
//! is small only when the likely states are unlikely to be reached. Then (`c_t < MIN_SCALE`) the frame is
//! redone with the densities in the log domain (`ln(pred_j) + log b_j`, normalised by log-sum-exp), and if
//! even that leaves almost nothing, entirely in the log domain; so the result is finite for finite input.
//! Why a threshold and not only `c_t == 0`: after `alpha /= c_t`, a state whose product underflowed f32
//! (below 1.4e-45) is lost although its share `product / c_t` may be 1e-12; with `c_t >= 1e-10` the lost
//! shares are below 1e-35, past what an f32 alpha can hold anyway.
//!
//! That is enough when every transition has probability at least `MIN_DENSE_TRANSITION` (1e-30): a state
//! whose share f32 lost is still reached from the leading states, so nothing that matters is lost. A
//! model with sparse transitions loses shares that no other state gives back (a test found a 600-nat error
//! when they were needed later): banded models keep those shares as their ln ([`crate::banded`]), and the
//! others (exact zeros with backward transitions, or transitions below 1e-30) run entirely in the log
//! domain ([`log_step`]), keeping `ln alpha`.

use marionette_protocol::table::MAX_STATES;

use crate::arrays::{Arrays, Scratch};
use crate::kernels::{log_densities, log_sum_exp, predict, MAX_QUADRATIC};
use crate::log_add::{log_add, DEAD, NO_PATH};
use crate::math::{exp, exp_normal, ln, EXP_NORMAL_FROM};

/// Below this the scale `c_t` is too small to trust in f32: the frame is redone in the log domain.
pub const MIN_SCALE: f32 = 1e-10;
/// Below this share of the best density the mixed step may miss terms that underflowed in `pred_j`.
const MIN_MIXED_LOG: f32 = -69.0; // ln 1e-30
/// A log transition at or below this is a zero (tables write zeros as `LOG_ZERO` = -1e4).
pub(crate) const ZERO_TRANSITION_LOG: f32 = -5.0e3;
/// Models with a transition below this (and not banded) run in the log domain (see the module docs).
pub const MIN_DENSE_TRANSITION: f32 = 1e-30;

/// The forward state of one model: RAM per model is `4 * (MAX_STATES + 3)` bytes.
#[derive(Debug, Clone, Copy)]
pub struct Forward {
    /// State `j`'s share, or its ln when bit `j` of `log_states` is set (a chain's: see `open`).
    pub(crate) alpha: [f32; MAX_STATES],
    pub(crate) log_likelihood: f32,
    /// States whose `alpha` holds the ln of their share.
    pub(crate) log_states: u16,
    /// States whose `alpha` holds a non-zero share (banded models; the others leave it 0).
    pub(crate) linear_states: u16,
    /// Chains ([`crate::chain`]): the states below this can be non-zero and their `alpha` is
    /// `ln alpha_j - log_likelihood`, not normalised (the log-likelihood adds their log-sum-exp); 0 for
    /// the other steps.
    pub(crate) open: u16,
    /// Chains: frames since their values were last shifted. (`open` and `age` are u16 so that the
    /// struct has no padding: an array of them is then cleared in place, with no temporary.)
    pub(crate) age: u16,
}

impl Forward {
    /// A state before any frame.
    pub const fn new() -> Self {
        Self {
            alpha: [0.0; MAX_STATES],
            log_likelihood: 0.0,
            log_states: 0,
            linear_states: 0,
            open: 0,
            age: 0,
        }
    }

    /// The forward variables: state `j`'s share of the forward probability, or its ln when bit `j` of
    /// [`Forward::log_states`] is set (every state of a model that runs in the log domain, the states of
    /// a banded model whose share is tiny; a chain's, on the scale of its log-likelihood so far).
    pub fn alpha(&self) -> &[f32; MAX_STATES] {
        &self.alpha
    }

    /// The states whose [`Forward::alpha`] is a ln (bit `j` for state `j`).
    pub fn log_states(&self) -> u16 {
        self.log_states
    }

    /// log P(frames so far | model).
    pub fn log_likelihood(&self) -> f32 {
        let open = (self.open as usize).min(MAX_STATES);
        if open == 0 {
            return self.log_likelihood;
        }
        // By the chain step's own log_add (a few ulp, no exp or ln per state).
        let sum = self.alpha[..open]
            .iter()
            .fold(DEAD, |acc, &v| log_add(acc, v));
        match sum {
            // No path left (a validated table cannot make one): a finite, very poor score.
            rest if rest.is_nan() || rest < NO_PATH => self.log_likelihood - MAX_QUADRATIC,
            rest => self.log_likelihood + rest,
        }
    }
}

impl Default for Forward {
    fn default() -> Self {
        Self::new()
    }
}

/// A frame of a model that runs in the log domain: `f.alpha` holds `ln alpha`, normalised so that its
/// log-sum-exp is 0.
#[inline(never)]
pub(crate) fn log_step(a: &Arrays<'_>, f: &mut Forward, x: &[f32], first: bool) {
    let n = a.n;
    let mut logb = [0f32; MAX_STATES];
    let _ = log_densities::<true>(a, x, &mut logb, n);
    let mut la = [f32::NEG_INFINITY; MAX_STATES];
    let mut terms = [f32::NEG_INFINITY; MAX_STATES];
    for j in 0..n {
        let prior = if first {
            a.log_init[j]
        } else {
            // Only the transitions that exist: a left-to-right column has two.
            let mut live = 0;
            for (&al, &lt) in f
                .alpha
                .iter()
                .zip(a.log_trans[j..].iter().step_by(n))
                .take(n)
            {
                if lt > ZERO_TRANSITION_LOG {
                    terms[live] = al + lt;
                    live += 1;
                }
            }
            log_sum_exp(&terms[..live])
        };
        la[j] = prior + logb[j];
    }
    let total = log_sum_exp(&la[..n]);
    if !total.is_finite() {
        // No path at all (every prior impossible): a finite, very poor score, and a fresh start.
        f.log_likelihood += -MAX_QUADRATIC;
        f.alpha[..n].iter_mut().for_each(|l| *l = 0.0);
        f.log_states = all_states(n);
        return;
    }
    for (l, v) in f.alpha.iter_mut().zip(&la).take(n) {
        *l = v - total;
    }
    f.log_likelihood += total;
    f.log_states = all_states(n);
}

/// The bits of states `0..n`.
pub(crate) fn all_states(n: usize) -> u16 {
    ((1u32 << n) - 1) as u16
}

/// The frame in the log domain, for when the scaled step underflows.
fn log_domain_step(a: &Arrays<'_>, f: &mut Forward, logb: &[f32; MAX_STATES], first: bool) {
    let n = a.n;
    let mut la = [f32::NEG_INFINITY; MAX_STATES];
    let mut log_alpha = [f32::NEG_INFINITY; MAX_STATES];
    for (l, &al) in log_alpha.iter_mut().zip(&f.alpha).take(n) {
        if al > 0.0 {
            *l = ln(al);
        }
    }
    let mut terms = [f32::NEG_INFINITY; MAX_STATES];
    for j in 0..n {
        let prior = if first {
            a.log_init[j]
        } else {
            for (i, t) in terms.iter_mut().enumerate().take(n) {
                *t = log_alpha[i] + a.log_trans[i * n + j];
            }
            log_sum_exp(&terms[..n])
        };
        la[j] = prior + logb[j];
    }
    let total = log_sum_exp(&la[..n]);
    if total == f32::NEG_INFINITY {
        // Unreachable with a validated table (finite log probabilities, alpha summing to 1); keep a
        // finite, very poor score rather than poisoning the ranking.
        f.log_likelihood += -MAX_QUADRATIC;
        return;
    }
    for (al, l) in f.alpha.iter_mut().zip(&la).take(n) {
        *al = exp(l - total);
    }
    f.log_likelihood += total;
}

/// The scaled step (dense models).
#[inline(always)]
pub(crate) fn step(a: &Arrays<'_>, f: &mut Forward, x: &[f32], first: bool, scratch: &mut Scratch) {
    let n = a.n;
    // Log-densities, then (in place) the scaled products pred_j * b'_j.
    let Scratch { dens, next } = scratch;
    let top = log_densities::<false>(a, x, dens, n);
    if first {
        for (v, &l) in next.iter_mut().zip(a.log_init) {
            *v = exp(l);
        }
    } else {
        predict(n, &f.alpha, a.trans, next);
    }
    let mut c = 0.0;
    for (d, &v) in dens.iter_mut().zip(next.iter()).take(n) {
        // z <= 0. Below -87 the product is under 1.2e-38 of the best state's: 0 (and no call in the
        // loop, so its constants stay in registers).
        let z = *d - top;
        *d = if z >= EXP_NORMAL_FROM {
            v * exp_normal(z)
        } else {
            0.0
        };
        c += *d;
    }
    if c >= MIN_SCALE {
        let inv = 1.0 / c;
        for (al, v) in f.alpha.iter_mut().zip(dens.iter()).take(n) {
            *al = v * inv;
        }
        f.log_likelihood += ln(c) + top;
        return;
    }
    unscaled_step(a, f, x, next, first);
}

/// The rare frames whose scale `c_t` is tiny (kept out of line: the common path stays small).
#[inline(never)]
fn unscaled_step(
    a: &Arrays<'_>,
    f: &mut Forward,
    x: &[f32],
    next: &[f32; MAX_STATES],
    first: bool,
) {
    let n = a.n;
    let mut logb = [0f32; MAX_STATES];
    let top = log_densities::<true>(a, x, &mut logb, n);
    // Mixed step: predictions stay linear (they sum to 1), densities go through the log domain.
    let mut la = [f32::NEG_INFINITY; MAX_STATES];
    for ((l, &v), &lb) in la.iter_mut().zip(next).zip(&logb).take(n) {
        if v > 0.0 {
            *l = ln(v) + (lb - top);
        }
    }
    let total = log_sum_exp(&la[..n]);
    if total >= MIN_MIXED_LOG {
        for (al, l) in f.alpha.iter_mut().zip(&la).take(n) {
            *al = exp(l - total);
        }
        f.log_likelihood += total + top;
    } else {
        log_domain_step(a, f, &logb, first);
    }
}
