//! The step of chains: banded models of band 1 or 2 (the learner's left-to-right models), the hot path of
//! real sessions, wholly in the log domain and the same work for every state:
//!
//! `s_j(t) = ln sum_{k <= B} e^(s_{j-k}(t-1) + ln a_{j-k,j}) + log b_j(x_t)`, with `log b_j` the quadratic
//! form itself (no `exp`) and the log-sum-exp of the `B + 1` terms by [`crate::log_add`] (a table, no `exp`
//! or `ln`). No value can underflow, so nothing is kept in another form and nothing is renormalised
//! for accuracy; a zero transition or an unreached state is [`DEAD`] (finite: no branch for it).
//!
//! `Forward::alpha` holds `s_j = ln alpha_j(t) - Forward::log_likelihood` for the states below
//! `Forward::open` (those a chain can have reached; the others are 0), so the log-likelihood is
//! `log_likelihood + ln sum_j e^(s_j)`, summed when it is asked for. Every `SHIFT_EVERY` frames the
//! largest `s_j` is moved into `log_likelihood`, which keeps the values within a few dozen nats of 0
//! (f32 rounding grows with them).
//!
//! The quadratic forms are computed inside the state loop; a frame whose features could make one of
//! them huge or NaN (beyond the model's [`safe_radius`]) computes them first and clamps them, as the
//! other steps do.

use marionette_protocol::table::MAX_STATES;

use crate::arrays::{Arrays, Scratch};
use crate::forward::{all_states, Forward, ZERO_TRANSITION_LOG};
use crate::kernels::{log_densities, MAX_QUADRATIC};
use crate::log_add::{log_add_in, softplus_table, DEAD, NO_PATH};

/// Frames between two shifts of the values (see the module docs).
const SHIFT_EVERY: u16 = 8;

/// True when a transition of the band is an exact zero (the table's `LOG_ZERO`), so that the chain step
/// must make it `-inf` (`at(k)` is `ln a_k`, row-major).
pub(crate) fn has_zero(n: usize, band: u8, at: impl Fn(usize) -> f32) -> bool {
    let band = band as usize;
    (0..n).any(|i| (i..n.min(i + band + 1)).any(|j| at(i * n + j) <= ZERO_TRANSITION_LOG))
}

/// Features whose every coordinate is within this of 0 give every state a quadratic form below
/// `MAX_QUADRATIC` (0 when no feature does): `|z_r| <= S max_c |x_c - mu_c|` with `S` the sum of the
/// `|U_rc|` of a state, so `q <= d (S (r + max |mu|))^2`.
pub(crate) fn safe_radius(a: &Arrays<'_>) -> f32 {
    let (d, p) = (a.d.max(1), a.d * (a.d + 1) / 2);
    let mut worst = 0.0f64;
    for (mu, u) in a.means.chunks_exact(d).zip(a.chol.chunks_exact(p.max(1))) {
        let s: f64 = u.iter().map(|v| (*v as f64).abs()).sum();
        let m = mu.iter().fold(0.0f64, |m, v| m.max((*v as f64).abs()));
        if !s.is_finite() || !m.is_finite() {
            return 0.0;
        }
        // r such that d (s (r + m))^2 <= MAX_QUADRATIC / 4, with room for rounding.
        let r = libm::sqrt(MAX_QUADRATIC as f64 / 4.0 / d as f64) / s.max(f64::MIN_POSITIVE) - m;
        worst = if worst == 0.0 { r } else { worst.min(r) };
    }
    worst.clamp(0.0, f32::MAX as f64 * 0.5) as f32
}

/// One frame of a chain of band `B` (`ZEROS` when [`has_zero`]); `first` for the demonstration's first
/// frame; `radius` is the model's [`safe_radius`]. Out of line: its own registers.
#[inline(never)]
pub(crate) fn chain_step<const B: usize, const ZEROS: bool>(
    a: &Arrays<'_>,
    f: &mut Forward,
    x: &[f32],
    first: bool,
    radius: f32,
    scratch: &mut Scratch,
) {
    let n = a.n.min(MAX_STATES);
    if first {
        return first_frame(a, f, x);
    }
    let open = (f.open as usize + B).min(n);
    f.open = open as u16;
    f.log_states = all_states(open);
    let near = x.iter().all(|v| v.abs() <= radius);
    match (
        near,
        x,
        a.means.as_chunks::<2>().0,
        a.chol.as_chunks::<3>().0,
    ) {
        (true, &[x0, x1, ..], means, chol) if a.d == 2 => {
            let dens = means
                .iter()
                .zip(chol)
                .zip(a.log_norm)
                .map(|((mu, u), &ln_norm)| density2(mu, u, ln_norm, x0, x1));
            frame::<B, ZEROS>(a, &mut f.alpha, open, dens)
        }
        _ => {
            let dens = &mut scratch.dens;
            let _ = log_densities::<true>(a, x, dens, open);
            frame::<B, ZEROS>(a, &mut f.alpha, open, dens.iter().copied())
        }
    }
    f.age += 1;
    if f.age >= SHIFT_EVERY {
        shift(f);
    }
}

/// `log b_j(x)` of a 2-D state, inline in the state loop.
#[inline(always)]
fn density2(mu: &[f32; 2], u: &[f32; 3], ln_norm: f32, x0: f32, x1: f32) -> f32 {
    let (d0, d1) = (x0 - mu[0], x1 - mu[1]);
    let z0 = u[0] * d0;
    let z1 = u[1] * d0 + u[2] * d1;
    ln_norm - 0.5 * (z0 * z0 + z1 * z1)
}

/// `s_i + ln a_ij` ([`DEAD`] for a zero transition when `ZEROS`).
#[inline(always)]
fn term<const ZEROS: bool>(s: f32, lt: f32) -> f32 {
    if ZEROS && lt <= ZERO_TRANSITION_LOG {
        DEAD
    } else {
        s + lt
    }
}

/// The states below `open` in place, lowest first (a state's inputs are itself and the `B` before it,
/// whose old values are carried); `dens` gives `log b_j(x)` from state 0 on.
#[inline(always)]
fn frame<const B: usize, const ZEROS: bool>(
    a: &Arrays<'_>,
    alpha: &mut [f32; MAX_STATES],
    open: usize,
    mut dens: impl Iterator<Item = f32>,
) {
    let n = a.n;
    let (Some(lt), Some(alpha)) = (a.log_trans.get(..n * n), alpha.get_mut(..open)) else {
        return;
    };
    let table = softplus_table();
    // Old values of states j - 1 and j - 2.
    let (mut prev1, mut prev2) = (DEAD, DEAD);
    // The first `B` states have fewer inputs.
    let (head, tail) = alpha.split_at_mut(B.min(open));
    for (j, s) in head.iter_mut().enumerate() {
        let cur = *s;
        let mut sum = term::<ZEROS>(cur, lt[j * (n + 1)]);
        if j >= 1 {
            sum = log_add_in(table, sum, term::<ZEROS>(prev1, lt[j * (n + 1) - n]));
        }
        *s = sum + dens.next().unwrap_or(DEAD);
        (prev2, prev1) = (prev1, cur);
    }
    // From state B on: chunk k of `lt[B..]` (stride n + 1) starts at a_(k)(k+B), so for state j = k + B
    // it holds a_(j-B)j first and a_(j-B+1)j at n; a_jj is the diagonal (for band 1, the chunk's last).
    let Some(rest) = lt.get(B..) else {
        return;
    };
    let chunks = rest.chunks_exact(n + 1);
    if B == 1 {
        for ((s, b), chunk) in tail.iter_mut().zip(dens).zip(chunks) {
            let cur = *s;
            if let [l1, .., l0] = chunk {
                *s = log_add_in(table, term::<ZEROS>(cur, *l0), term::<ZEROS>(prev1, *l1)) + b;
            }
            prev1 = cur;
        }
        return;
    }
    let own = lt.get(B * (n + 1)..).unwrap_or(&[]).iter().step_by(n + 1);
    for ((s, b), (chunk, &l0)) in tail.iter_mut().zip(dens).zip(chunks.zip(own)) {
        let cur = *s;
        if let [l2, .., l1] = chunk {
            let sum = log_add_in(table, term::<ZEROS>(cur, l0), term::<ZEROS>(prev1, *l1));
            *s = log_add_in(table, sum, term::<ZEROS>(prev2, *l2)) + b;
        }
        (prev2, prev1) = (prev1, cur);
    }
}

/// The first frame: `s_j = ln pi_j + log b_j(x)`, then shifted.
#[inline(never)]
fn first_frame(a: &Arrays<'_>, f: &mut Forward, x: &[f32]) {
    let n = a.n.min(MAX_STATES);
    let mut dens = [0f32; MAX_STATES];
    let _ = log_densities::<true>(a, x, &mut dens, n);
    f.log_likelihood = 0.0;
    let mut open = 0;
    for (j, (s, (&li, &lb))) in f
        .alpha
        .iter_mut()
        .zip(a.log_init.iter().zip(&dens))
        .enumerate()
        .take(n)
    {
        *s = if li > ZERO_TRANSITION_LOG {
            open = j + 1;
            li + lb
        } else {
            DEAD
        };
    }
    if open == 0 {
        // No initial state (a validated table has one): every state open, as after no path.
        open = n;
    }
    f.open = open as u16;
    f.log_states = all_states(open);
    f.linear_states = 0;
    shift(f);
}

/// Moves the largest value into `log_likelihood`. No value finite (no path at all, which a validated
/// table cannot make): a finite, very poor score and a fresh start, as the log-domain step makes.
#[cold]
#[inline(never)]
fn shift(f: &mut Forward) {
    f.age = 0;
    let open = (f.open as usize).min(MAX_STATES);
    let top = f.alpha[..open]
        .iter()
        .fold(DEAD, |m, &v| if v > m { v } else { m });
    if top.is_nan() || top < NO_PATH {
        f.log_likelihood += -MAX_QUADRATIC;
        f.alpha[..open].iter_mut().for_each(|s| *s = 0.0);
        return;
    }
    f.alpha[..open].iter_mut().for_each(|s| *s -= top);
    f.log_likelihood += top;
}
