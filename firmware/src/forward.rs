//! One frame of the forward algorithm for one model, as the streaming scorer runs it.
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
//! whose share f32 lost is still reached from the leading states, so nothing that matters is lost. Models
//! with sparser transitions (left-to-right chains with exact zeros) run entirely in the log domain, keeping
//! `ln alpha` (a test found a 600-nat error on such a model when its lost shares were needed later); they
//! cost about three times as much per frame (QEMU: 54k instead of 18.6k instructions for 12 models of 10
//! states made left-to-right).

use marionette_protocol::table::{ModelView, MAX_STATES};
use marionette_protocol::MAX_DIM;

use crate::kernels::{log_densities, log_sum_exp, max_of, predict, EXP_ZERO_BELOW};
use crate::math::{exp, ln};

/// Below this the scale `c_t` is too small to trust in f32: the frame is redone in the log domain.
pub const MIN_SCALE: f32 = 1e-10;
/// Below this share of the best density the mixed step may miss terms that underflowed in `pred_j`.
const MIN_MIXED_LOG: f32 = -69.0; // ln 1e-30
/// A log transition at or below this is a zero (tables write zeros as `LOG_ZERO` = -1e4).
const ZERO_TRANSITION_LOG: f32 = -5.0e3;
/// Models with a transition below this run in the log domain (see the module docs).
pub const MIN_DENSE_TRANSITION: f32 = 1e-30;
/// Largest quadratic form used; keeps log-densities finite for huge (finite) features.
pub(crate) const MAX_QUADRATIC: f32 = 1e30;

/// The forward state of one model: RAM per model is `4 * (MAX_STATES + 2)` bytes.
#[derive(Debug, Clone, Copy)]
pub struct Forward {
    alpha: [f32; MAX_STATES],
    log_likelihood: f32,
    log_domain: bool,
}

impl Forward {
    /// A state before any frame.
    pub const fn new() -> Self {
        Self {
            alpha: [0.0; MAX_STATES],
            log_likelihood: 0.0,
            log_domain: false,
        }
    }

    /// The normalised forward variables: `alpha` (summing to 1), or `ln alpha` for a model that runs in the
    /// log domain ([`Forward::is_log_domain`]).
    pub fn alpha(&self) -> &[f32; MAX_STATES] {
        &self.alpha
    }

    /// Sets the domain before the first frame (the scorer decides it once per demonstration).
    pub(crate) fn set_log_domain(&mut self, log_domain: bool) {
        self.log_domain = log_domain;
    }

    /// True when the model runs in the log domain (it has transitions below `MIN_DENSE_TRANSITION`).
    pub fn is_log_domain(&self) -> bool {
        self.log_domain
    }

    /// log P(frames so far | model).
    pub fn log_likelihood(&self) -> f32 {
        self.log_likelihood
    }
}

impl Default for Forward {
    fn default() -> Self {
        Self::new()
    }
}

/// A model's arrays as plain f32 slices (the table read in place).
#[derive(Clone, Copy)]
pub(crate) struct Arrays<'a> {
    pub(crate) n: usize,
    pub(crate) d: usize,
    pub(crate) log_init: &'a [f32],
    pub(crate) log_trans: &'a [f32],
    pub(crate) trans: &'a [f32],
    pub(crate) means: &'a [f32],
    pub(crate) chol: &'a [f32],
    pub(crate) log_norm: &'a [f32],
}

impl<'a> Arrays<'a> {
    /// `None` when the table bytes are not 4-byte aligned (or the record is short).
    #[inline(always)]
    fn of(m: &ModelView<'a>) -> Option<Self> {
        let (n, d) = (m.n_states.min(MAX_STATES), m.dim.min(MAX_DIM));
        let p = d * (d + 1) / 2;
        Some(Self {
            n,
            d,
            log_init: m.log_init.as_slice()?.get(..n)?,
            log_trans: m.log_trans.as_slice()?.get(..n * n)?,
            trans: m.trans.as_slice()?.get(..n * n)?,
            means: m.means.as_slice()?.get(..n * d)?,
            chol: m.chol.as_slice()?.get(..n * p)?,
            log_norm: m.log_norm.as_slice()?.get(..n)?,
        })
    }
}

impl<'a> Arrays<'a> {
    /// The arrays of a model of `n` states in `d` dimensions starting at word `at` of an aligned table.
    #[inline(always)]
    pub(crate) fn at(words: &'a [f32], at: usize, n: usize, d: usize) -> Option<Self> {
        let p = d * (d + 1) / 2;
        let w = words.get(at..)?;
        let (log_init, w) = w.split_at_checked(n)?;
        let (log_trans, w) = w.split_at_checked(n * n)?;
        let (trans, w) = w.split_at_checked(n * n)?;
        let (means, w) = w.split_at_checked(n * d)?;
        let (chol, w) = w.split_at_checked(n * p)?;
        let log_norm = w.get(..n)?;
        Some(Self {
            n,
            d,
            log_init,
            log_trans,
            trans,
            means,
            chol,
            log_norm,
        })
    }
}

/// Per-frame scratch, so that the step does not clear arrays per model.
pub(crate) struct Scratch {
    dens: [f32; MAX_STATES],
    next: [f32; MAX_STATES],
}

impl Scratch {
    pub(crate) const fn new() -> Self {
        Self {
            dens: [0.0; MAX_STATES],
            next: [0.0; MAX_STATES],
        }
    }
}

/// Room for the arrays of the largest model, for tables that are not aligned.
const SCRATCH: usize = MAX_STATES * (2 + 2 * MAX_STATES + MAX_DIM + MAX_DIM * (MAX_DIM + 1) / 2);

/// A frame of a model that runs in the log domain: `f.alpha` holds `ln alpha`, normalised so that its
/// log-sum-exp is 0.
#[inline(never)]
pub(crate) fn log_step(a: &Arrays<'_>, f: &mut Forward, x: &[f32], first: bool) {
    let n = a.n;
    let mut logb = [0f32; MAX_STATES];
    log_densities::<true>(a, x, &mut logb);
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
        return;
    }
    for (l, v) in f.alpha.iter_mut().zip(&la).take(n) {
        *l = v - total;
    }
    f.log_likelihood += total;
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

/// One frame of the scaled forward recursion for one model; `first` for the demo's first frame.
pub fn forward_step(m: &ModelView<'_>, f: &mut Forward, x: &[f32], first: bool) {
    match Arrays::of(m) {
        Some(a) if x.len() >= a.d => step_any(&a, f, x, first, &mut Scratch::new()),
        Some(_) => {}
        None => step_unaligned(m, f, x, first),
    }
}

/// Copies the arrays of an unaligned table to the stack first (host buffers; never on the device).
#[inline(never)]
fn step_unaligned(m: &ModelView<'_>, f: &mut Forward, x: &[f32], first: bool) {
    let mut buf = [0f32; SCRATCH];
    let mut at = 0;
    let parts = [
        m.log_init,
        m.log_trans,
        m.trans,
        m.means,
        m.chol,
        m.log_norm,
    ];
    let mut ranges = [(0, 0); 6];
    for (r, part) in ranges.iter_mut().zip(parts) {
        let n = part.len().min(SCRATCH - at);
        for (b, v) in buf[at..at + n].iter_mut().zip(part.iter()) {
            *b = v;
        }
        *r = (at, at + n);
        at += n;
    }
    let s = |k: usize| &buf[ranges[k].0..ranges[k].1];
    let (n, d) = (m.n_states.min(MAX_STATES), m.dim.min(MAX_DIM));
    let a = Arrays {
        n,
        d,
        log_init: s(0),
        log_trans: s(1),
        trans: s(2),
        means: s(3),
        chol: s(4),
        log_norm: s(5),
    };
    let complete = a.log_init.len() == n
        && a.trans.len() == n * n
        && a.means.len() == n * d
        && a.log_norm.len() == n;
    if complete && a.chol.len() == n * d * (d + 1) / 2 && a.log_trans.len() == n * n && x.len() >= d
    {
        step_any(&a, f, x, first, &mut Scratch::new());
    }
}

/// True when a model's transitions are too sparse for the scaled step (see the module docs).
pub(crate) fn needs_log_domain(a: &Arrays<'_>) -> bool {
    a.trans.iter().any(|&t| t < MIN_DENSE_TRANSITION)
}

/// A frame in whichever domain the model runs in (decided at its first frame).
#[inline(always)]
pub(crate) fn step_any(
    a: &Arrays<'_>,
    f: &mut Forward,
    x: &[f32],
    first: bool,
    scratch: &mut Scratch,
) {
    if first {
        f.log_domain = needs_log_domain(a);
    }
    if f.log_domain {
        log_step(a, f, x, first);
    } else {
        step(a, f, x, first, scratch);
    }
}

/// The scaled step (dense models).
#[inline(always)]
pub(crate) fn step(a: &Arrays<'_>, f: &mut Forward, x: &[f32], first: bool, scratch: &mut Scratch) {
    let n = a.n;
    // Log-densities, then (in place) the scaled products pred_j * b'_j.
    let Scratch { dens, next } = scratch;
    log_densities::<false>(a, x, dens);
    let top = max_of(&dens[..n]);
    if first {
        for (v, &l) in next.iter_mut().zip(a.log_init) {
            *v = exp(l);
        }
    } else {
        predict(n, &f.alpha, a.trans, next);
    }
    let mut c = 0.0;
    for (d, &v) in dens.iter_mut().zip(next.iter()).take(n) {
        // expf is exactly 0 below -104: skip the call for states far from the frame.
        let z = *d - top;
        *d = if z > EXP_ZERO_BELOW { v * exp(z) } else { 0.0 };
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
    log_densities::<true>(a, x, &mut logb);
    let top = max_of(&logb[..n]);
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

/// log P(frames | model) of a whole sequence (`frames` row-major, `model.dim` values per frame).
pub fn score_sequence(m: &ModelView<'_>, frames: &[f32]) -> f32 {
    let mut f = Forward::new();
    for (t, x) in frames.chunks_exact(m.dim.max(1)).enumerate() {
        forward_step(m, &mut f, x, t == 0);
    }
    f.log_likelihood
}
