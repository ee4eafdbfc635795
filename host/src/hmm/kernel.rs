//! The hot loops of scoring and of Baum-Welch's E-step, over a form of the model laid out for them.
//!
//! [`inference`](super::inference) holds the plain algorithms; this module runs the same recursions (the
//! scaled forward pass with a per-frame shift, the backward pass rescaled per frame) laid out for speed:
//! - states are padded to a multiple of four and every per-state loop goes over blocks of four with a
//!   constant inner bound, so that the compiler vectorises it and checks no bounds;
//! - the shifted emissions `exp(log b_j − m_t)` use a branch-free `exp` that vectorises with them (libm's is a
//!   call per value);
//! - 2-D emission parameters are stored parameter-major within each block, so a frame's log-densities are
//!   one vector loop rather than a call per state;
//! - transitions are stored as diagonals `d_k[i] = a_{i,i+k}` (a left-to-right model has two), applied as
//!   shifted vector loops over buffers with `slack` zeros on either side;
//! - the backward pass and the sufficient statistics run in one sweep, reusing `e_{t+1} β̂_{t+1}` for both,
//!   and buffers are reused from one sequence to the next.
//!
//! A sequence that the scaled pass cannot hold (a reachable state's share falls below f64's range) is
//! reported to the caller, which redoes it in the log domain, as before.

use super::inference::{log_domain_from, UNDERFLOW};
use super::train::Moments;
use super::{GaussianHmm, Sequence};

/// Whether the hot loops can run with AVX2: the same code compiled for four f64 lanes a vector instead of
/// SSE2's two (the block layout is made for it). Rust never fuses a multiply and an add on its own, so both
/// versions round alike and give bit-identical results.
#[cfg(target_arch = "x86_64")]
#[inline]
fn avx2() -> bool {
    std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
}

/// States are padded to a multiple of this.
const LANES: usize = 4;
type Block = [f64; LANES];

// Block arithmetic on values: every operand is loaded before the result is stored, so the compiler can
// use one vector instruction per operation without proving that the blocks do not overlap.
#[inline(always)]
fn add(a: Block, b: Block) -> Block {
    std::array::from_fn(|i| a[i] + b[i])
}

#[inline(always)]
fn mul(a: Block, b: Block) -> Block {
    std::array::from_fn(|i| a[i] * b[i])
}

#[inline(always)]
fn splat(v: f64) -> Block {
    [v; LANES]
}

#[inline(always)]
fn blocks(v: &[f64]) -> &[Block] {
    v.as_chunks().0
}

#[inline(always)]
fn blocks_mut(v: &mut [f64]) -> &mut [Block] {
    v.as_chunks_mut().0
}

/// Four states' 2-D emission parameters: mean, precision factor `[u00, u10, u11]`, log-normaliser.
#[derive(Clone, Copy, Default)]
struct PlaneBlock {
    mx: Block,
    my: Block,
    u00: Block,
    u10: Block,
    u11: Block,
    norm: Block,
}

/// Four states' weighted 2-D moments: occupancy, `Σ γx`, `Σ γy`, `Σ γx²`, `Σ γxy`, `Σ γy²`.
#[derive(Clone, Copy, Default)]
struct MomentBlock {
    occ: Block,
    sx: Block,
    sy: Block,
    sxx: Block,
    sxy: Block,
    syy: Block,
}

/// A model compiled for the hot loops (it borrows the model for its densities in other dimensions).
pub(crate) struct Kernel<'a> {
    hmm: &'a GaussianHmm,
    /// Real and padded state counts.
    n: usize,
    np: usize,
    start: Vec<f64>,
    /// The offsets `k` of the diagonals that hold a non-zero transition, and the diagonals themselves
    /// (`np` each, zero where `i + k` falls outside the states).
    offsets: Vec<isize>,
    diags: Vec<f64>,
    /// The largest `|k|`: shifted buffers carry this many zeros on either side.
    slack: usize,
    /// 2-D emissions (empty in other dimensions).
    plane: Vec<PlaneBlock>,
    /// Every state can be entered from some state, so once all are reachable they stay so.
    entered: bool,
}

/// Buffers reused from one sequence to the next.
#[derive(Default)]
pub(crate) struct Workspace {
    log_b: Vec<f64>,
    emit: Vec<f64>,
    alpha: Vec<f64>,
    /// The shift `m_t` of each frame.
    shift: Vec<f64>,
    /// Per-frame rows: a slack-padded one, then plain ones.
    wide: Vec<f64>,
    rows: Vec<f64>,
}

/// Expected sufficient statistics, summed over sequences in the kernel's layout.
pub(crate) struct Accumulator {
    pub start: Vec<f64>,
    /// `Σ ξ` per diagonal, `offsets.len() x np`.
    xi: Vec<f64>,
    plane: Vec<MomentBlock>,
    /// Other dimensions: one set of moments per state.
    moments: Vec<Moments>,
    /// Weighted log-likelihood, frames and sequence weight.
    pub ll: f64,
    pub frames: f64,
    pub weight: f64,
}

/// A sum of per-frame log-scales `m_t + ln c_t`, taking a logarithm only every few hundred frames.
#[derive(Clone, Copy)]
struct LogScale {
    shifts: f64,
    logs: f64,
    product: f64,
}

impl LogScale {
    fn new() -> Self {
        LogScale {
            shifts: 0.0,
            logs: 0.0,
            product: 1.0,
        }
    }

    /// Adds `m + ln c` for a frame, with `c` in `[1e-200, n]`.
    #[inline(always)]
    fn add(&mut self, m: f64, c: f64) {
        self.shifts += m;
        self.product *= c;
        // Kept within 1e±100, so the next factor cannot take it out of range.
        if !(1e-100..=1e100).contains(&self.product) {
            self.logs += self.product.ln();
            self.product = 1.0;
        }
    }

    fn value(&self) -> f64 {
        self.shifts + self.logs + self.product.ln()
    }
}

/// Which states can be occupied at the current frame (structurally), padded states never.
struct Reach {
    now: Vec<bool>,
    next: Vec<bool>,
    all: bool,
}

impl Reach {
    fn new(k: &Kernel) -> Self {
        let now: Vec<bool> = k.start.iter().map(|&p| p > 0.0).collect();
        let all = k.entered && now[..k.n].iter().all(|&r| r);
        Reach {
            next: vec![false; k.np],
            now,
            all,
        }
    }

    #[inline(always)]
    fn advance(&mut self, k: &Kernel) {
        if !self.all {
            self.advance_partial(k);
        }
    }

    #[inline(never)]
    fn advance_partial(&mut self, k: &Kernel) {
        self.next.iter_mut().for_each(|r| *r = false);
        for (&o, d) in k.offsets.iter().zip(k.diags.chunks_exact(k.np)) {
            for (i, &a) in d.iter().enumerate() {
                if self.now[i] && a > 0.0 {
                    self.next[(i as isize + o) as usize] = true;
                }
            }
        }
        std::mem::swap(&mut self.now, &mut self.next);
        self.all = k.entered && self.now[..k.n].iter().all(|&r| r);
    }

    /// Sets the log-densities of states that cannot be occupied to `−∞`, so that they neither set the
    /// frame's shift nor feed the backward pass.
    #[inline(always)]
    fn mask(&self, log_b: &mut [f64]) {
        if !self.all {
            for (l, &r) in log_b.iter_mut().zip(&self.now) {
                if !r {
                    *l = f64::NEG_INFINITY;
                }
            }
        }
    }

    /// A reachable state whose forward variable is exactly 0: its paths were lost to underflow.
    #[inline(always)]
    fn lost(&self, alpha: &[f64], n: usize) -> bool {
        if self.all {
            alpha[..n].contains(&0.0)
        } else {
            alpha.iter().zip(&self.now).any(|(a, r)| *r && *a == 0.0)
        }
    }
}

/// The largest value (`−∞` for none).
#[inline(always)]
fn max(v: &[f64]) -> f64 {
    let mut m = [f64::NEG_INFINITY; LANES];
    for &b in blocks(v) {
        m = std::array::from_fn(|i| if b[i] > m[i] { b[i] } else { m[i] });
    }
    m.into_iter()
        .fold(f64::NEG_INFINITY, |a, b| if b > a { b } else { a })
}

/// `Σ a_i b_i`.
#[inline(always)]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut s = [0.0; LANES];
    for (&a, &b) in blocks(a).iter().zip(blocks(b)) {
        s = add(s, mul(a, b));
    }
    s.iter().sum()
}

/// `v *= c`.
#[inline(always)]
fn scale(v: &mut [f64], c: f64) {
    for b in blocks_mut(v) {
        *b = mul(*b, splat(c));
    }
}

/// `out = exp(min(l − m, 0))`.
#[inline(always)]
fn shifted_exp(log_b: &[f64], m: f64, out: &mut [f64]) {
    for (o, &l) in blocks_mut(out).iter_mut().zip(blocks(log_b)) {
        *o = std::array::from_fn(|i| {
            let d = l[i] - m;
            exp_nonpositive(if d < 0.0 { d } else { 0.0 })
        });
    }
}

/// `e^x` for `x ≤ 0` (`0` below −708, where f64 would go subnormal), branch-free so that a loop of them
/// vectorises: written here because libm's `exp` is a call per value and `wide`'s general `exp` (with its
/// special cases) measured slower than libm on SSE2. Range reduction `x = k ln 2 + r`, `|r| ≤ ln 2 / 2`,
/// then the Taylor polynomial of degree 12 (truncation error below 2e-16 relative), evaluated by Estrin's
/// scheme for a short dependency chain, and `2^k` built in the exponent bits.
#[inline(always)]
fn exp_nonpositive(x: f64) -> f64 {
    const LOG2_E: f64 = std::f64::consts::LOG2_E;
    // ln 2 split so that k · LN2_HI is exact for |k| < 2^11 (fdlibm's constants).
    const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
    const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
    // Adding 1.5 · 2^52 rounds to an integer and leaves it in the low mantissa bits.
    const ROUND: f64 = 6_755_399_441_055_744.0;
    let under = x < -708.0;
    let x = if under { -708.0 } else { x };
    let y = x * LOG2_E + ROUND;
    let k = y - ROUND;
    let r = (x - k * LN2_HI) - k * LN2_LO;
    // Σ r^i / i!, i = 0..=12, by Estrin's scheme.
    let r2 = r * r;
    let r4 = r2 * r2;
    let r8 = r4 * r4;
    let p01 = 1.0 + r;
    let p23 = 1.0 / 2.0 + r * (1.0 / 6.0);
    let p45 = 1.0 / 24.0 + r * (1.0 / 120.0);
    let p67 = 1.0 / 720.0 + r * (1.0 / 5040.0);
    let p89 = 1.0 / 40_320.0 + r * (1.0 / 362_880.0);
    let p1011 = 1.0 / 3_628_800.0 + r * (1.0 / 39_916_800.0);
    let p12 = 1.0 / 479_001_600.0;
    let p03 = p01 + r2 * p23;
    let p47 = p45 + r2 * p67;
    let p811 = p89 + r2 * p1011;
    let p812 = p811 + r4 * p12;
    let p = (p03 + r4 * p47) + r8 * p812;
    // k ∈ [−1022, 0]: the integer sits in y's low bits, two's complement.
    let k_int = y.to_bits().wrapping_sub(ROUND.to_bits()) as i64;
    let scale = f64::from_bits(((k_int + 1023) << 52) as u64);
    if under {
        0.0
    } else {
        p * scale
    }
}

impl<'a> Kernel<'a> {
    pub fn new(hmm: &'a GaussianHmm) -> Self {
        let n = hmm.n_states();
        let np = n.div_ceil(LANES) * LANES;
        let mut start = vec![0.0; np];
        start[..n].copy_from_slice(hmm.start());
        let trans = hmm.trans();
        let (mut offsets, mut diags) = (Vec::new(), Vec::new());
        for k in 1 - n as isize..n as isize {
            let at = |i: usize| {
                let j = i as isize + k;
                if (0..n as isize).contains(&j) {
                    trans[i * n + j as usize]
                } else {
                    0.0
                }
            };
            if (0..n).any(|i| at(i) > 0.0) {
                offsets.push(k);
                diags.extend((0..np).map(|i| if i < n { at(i) } else { 0.0 }));
            }
        }
        let slack = offsets.iter().map(|k| k.unsigned_abs()).max().unwrap_or(0);
        let mut plane = Vec::new();
        if hmm.dim() == 2 {
            plane = vec![PlaneBlock::default(); np / LANES];
            for (j, g) in hmm.states().iter().enumerate() {
                let (b, i) = (&mut plane[j / LANES], j % LANES);
                let u = g.prec_chol();
                b.mx[i] = g.mean()[0];
                b.my[i] = g.mean()[1];
                b.u00[i] = u[0];
                b.u10[i] = u[2];
                b.u11[i] = u[3];
                b.norm[i] = g.log_norm();
            }
        }
        let entered = (0..n).all(|j| (0..n).any(|i| trans[i * n + j] > 0.0));
        Kernel {
            hmm,
            n,
            np,
            start,
            offsets,
            diags,
            slack,
            plane,
            entered,
        }
    }

    /// Length of a slack-padded row.
    fn wide_len(&self) -> usize {
        self.np + 2 * self.slack
    }

    /// The log-density of every state at `o` (`−∞` for padding), as `GaussianHmm::log_emissions`.
    #[inline(always)]
    fn emissions(&self, o: &[f64], out: &mut [f64]) {
        if self.plane.is_empty() {
            for (l, g) in out.iter_mut().zip(self.hmm.states()) {
                *l = g.log_density(o);
            }
        } else {
            let (x, y) = (o[0], o[1]);
            for (&p, l) in self.plane.iter().zip(blocks_mut(out)) {
                *l = std::array::from_fn(|i| {
                    let (a, b) = (x - p.mx[i], y - p.my[i]);
                    let (v0, v1) = (p.u00[i] * a, p.u10[i] * a + p.u11[i] * b);
                    let v = p.norm[i] - 0.5 * (v0 * v0 + v1 * v1);
                    // The floor of `Gaussian::log_density`.
                    if v < -1e300 {
                        -1e300
                    } else {
                        v
                    }
                });
            }
        }
        out[self.n..self.np].fill(f64::NEG_INFINITY);
    }

    /// `pred_j = Σ_i alpha_i a_ij`, diagonal by diagonal, into the slack-padded `wide` (its middle `np`
    /// values are the prediction).
    #[inline(always)]
    fn predict(&self, alpha: &[f64], wide: &mut [f64]) {
        wide.fill(0.0);
        for (&o, d) in self.offsets.iter().zip(self.diags.chunks_exact(self.np)) {
            let at = (self.slack as isize + o) as usize;
            let dst = &mut wide[at..at + self.np];
            for ((p, &a), &t) in blocks_mut(dst).iter_mut().zip(blocks(alpha)).zip(blocks(d)) {
                *p = add(*p, mul(a, t));
            }
        }
    }

    /// `out_i = Σ_j a_ij w_j` for the slack-padded `wide` holding `w` (the backward step).
    #[inline(always)]
    fn pull_back(&self, wide: &[f64], out: &mut [f64]) {
        out.fill(0.0);
        for (&o, d) in self.offsets.iter().zip(self.diags.chunks_exact(self.np)) {
            let at = (self.slack as isize + o) as usize;
            let src = &wide[at..at + self.np];
            for ((r, &t), &w) in blocks_mut(out).iter_mut().zip(blocks(d)).zip(blocks(src)) {
                *r = add(*r, mul(t, w));
            }
        }
    }

    /// One forward step from `pred` and the frame's emissions shifted by their maximum: writes the
    /// normalised `alpha` and returns `(m, c)` with `log P(o_t | o_<t) = m + ln c`. A frame whose mass
    /// underflows is redone in the log domain, re-shifting `emit` to the new `m`.
    #[inline(always)]
    fn step(&self, pred: &[f64], log_b: &[f64], emit: &mut [f64], alpha: &mut [f64]) -> (f64, f64) {
        let mut m = max(log_b);
        let mut c = [0.0; LANES];
        for ((a, &p), &e) in blocks_mut(alpha)
            .iter_mut()
            .zip(blocks(pred))
            .zip(blocks(emit))
        {
            *a = mul(p, e);
            c = add(c, *a);
        }
        let mut c: f64 = c.iter().sum();
        if c < UNDERFLOW {
            let mut lm = f64::NEG_INFINITY;
            for (a, (p, &l)) in alpha.iter_mut().zip(pred.iter().zip(log_b)) {
                *a = if *p > 0.0 {
                    p.ln() + l
                } else {
                    f64::NEG_INFINITY
                };
                lm = lm.max(*a);
            }
            c = 0.0;
            for a in alpha.iter_mut() {
                *a = (*a - lm).exp();
                c += *a;
            }
            m = lm;
            for (e, &l) in emit.iter_mut().zip(log_b) {
                let d = l - m;
                *e = if d < 0.0 { d.exp() } else { 1.0 };
            }
        }
        scale(alpha, 1.0 / c);
        (m, c)
    }

    /// `log P(x | λ)`: the scaled pass, continued in the log domain (exactly) from the last frame that
    /// held every path if a reachable state's share underflows. An empty sequence has likelihood 1.
    pub fn log_likelihood(&self, x: &Sequence) -> f64 {
        #[cfg(target_arch = "x86_64")]
        if avx2() {
            // SAFETY: the CPU has the features (checked just now).
            return unsafe { self.log_likelihood_avx2(x) };
        }
        self.log_likelihood_any(x)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn log_likelihood_avx2(&self, x: &Sequence) -> f64 {
        self.log_likelihood_any(x)
    }

    #[inline(always)]
    fn log_likelihood_any(&self, x: &Sequence) -> f64 {
        let (n, np, slack) = (self.n, self.np, self.slack);
        let mut buf = vec![0.0; 4 * np + self.wide_len()];
        let (alpha, rest) = buf.split_at_mut(np);
        let (prev, rest) = rest.split_at_mut(np);
        let (log_b, rest) = rest.split_at_mut(np);
        let (emit, wide) = rest.split_at_mut(np);
        let mut reach = Reach::new(self);
        wide[slack..slack + np].copy_from_slice(&self.start);
        let mut ll = LogScale::new();
        for (t, o) in x.frames().enumerate() {
            if t > 0 {
                self.predict(alpha, wide);
                reach.advance(self);
            }
            self.emissions(o, log_b);
            reach.mask(log_b);
            shifted_exp(log_b, max(log_b), emit);
            prev.copy_from_slice(alpha);
            let ll_prev = ll;
            let (m, c) = self.step(&wide[slack..slack + np], log_b, emit, alpha);
            ll.add(m, c);
            if reach.lost(alpha, n) {
                // Go on in the log domain from the last frame that held every path: ln α_{t−1} = ln α̂ + ll.
                let base = ll_prev.value();
                let from = (t > 0).then(|| prev[..n].iter().map(|a| a.ln() + base).collect());
                return log_domain_from(self.hmm, x, t, from);
            }
        }
        if x.is_empty() {
            0.0
        } else {
            ll.value()
        }
    }

    /// A fresh accumulator for this model's statistics.
    pub fn accumulator(&self) -> Accumulator {
        let d = self.hmm.dim();
        Accumulator {
            start: vec![0.0; self.np],
            xi: vec![0.0; self.offsets.len() * self.np],
            plane: vec![MomentBlock::default(); if d == 2 { self.np / LANES } else { 0 }],
            moments: if d == 2 {
                Vec::new()
            } else {
                (0..self.n).map(|_| Moments::new(d)).collect()
            },
            ll: 0.0,
            frames: 0.0,
            weight: 0.0,
        }
    }

    /// The scaled forward pass over all of `x` into `ws`; `None` when a reachable state's share underflowed
    /// (the caller then needs the log domain).
    #[inline(always)]
    fn forward(&self, x: &Sequence, ws: &mut Workspace) -> Option<f64> {
        let (np, slack) = (self.np, self.slack);
        let t_len = x.len();
        for v in [&mut ws.log_b, &mut ws.emit, &mut ws.alpha] {
            v.clear();
            v.resize(t_len * np, 0.0);
        }
        ws.shift.clear();
        ws.shift.resize(t_len, 0.0);
        ws.wide.clear();
        ws.wide.resize(self.wide_len(), 0.0);
        ws.rows.clear();
        ws.rows.resize(4 * np, 0.0);
        ws.wide[slack..slack + np].copy_from_slice(&self.start);
        let mut reach = Reach::new(self);
        let mut ll = LogScale::new();
        for (t, o) in x.frames().enumerate() {
            let (done, now) = ws.alpha.split_at_mut(t * np);
            if t > 0 {
                self.predict(&done[(t - 1) * np..], &mut ws.wide);
                reach.advance(self);
            }
            let log_b = &mut ws.log_b[t * np..(t + 1) * np];
            let emit = &mut ws.emit[t * np..(t + 1) * np];
            let alpha = &mut now[..np];
            self.emissions(o, log_b);
            reach.mask(log_b);
            shifted_exp(log_b, max(log_b), emit);
            let (m, c) = self.step(&ws.wide[slack..slack + np], log_b, emit, alpha);
            ws.shift[t] = m;
            ll.add(m, c);
            if reach.lost(alpha, self.n) {
                return None;
            }
        }
        Some(ll.value())
    }

    /// Adds the weighted expected statistics of `x` (weight `wt > 0`, non-empty) to `acc`: the forward
    /// pass, then the backward pass with `γ` and `Σ ξ` gathered in the same sweep. Returns false, adding
    /// nothing, when the scaled pass cannot hold the sequence.
    pub fn accumulate(
        &self,
        x: &Sequence,
        wt: f64,
        ws: &mut Workspace,
        acc: &mut Accumulator,
    ) -> bool {
        #[cfg(target_arch = "x86_64")]
        if avx2() {
            // SAFETY: the CPU has the features (checked just now).
            return unsafe { self.accumulate_avx2(x, wt, ws, acc) };
        }
        self.accumulate_any(x, wt, ws, acc)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn accumulate_avx2(
        &self,
        x: &Sequence,
        wt: f64,
        ws: &mut Workspace,
        acc: &mut Accumulator,
    ) -> bool {
        self.accumulate_any(x, wt, ws, acc)
    }

    #[inline(always)]
    fn accumulate_any(
        &self,
        x: &Sequence,
        wt: f64,
        ws: &mut Workspace,
        acc: &mut Accumulator,
    ) -> bool {
        let Some(ll) = self.forward(x, ws) else {
            return false;
        };
        let (np, slack) = (self.np, self.slack);
        let t_len = x.len();
        acc.ll += wt * ll;
        acc.frames += wt * t_len as f64;
        acc.weight += wt;
        // `wide` holds w = e_{t+1} β̂_{t+1} between zeros; the rows β̂_t, β̂_{t+1}, α̂_t ξ-weights, γ_t.
        ws.wide.fill(0.0);
        let (mut beta, rest) = ws.rows.split_at_mut(np);
        let (mut next, rest) = rest.split_at_mut(np);
        let (weighted, g) = rest.split_at_mut(np);
        beta.fill(1.0);
        for t in (0..t_len).rev() {
            let a = &ws.alpha[t * np..(t + 1) * np];
            // s_t, the factor β̂_t was divided by (none at the last frame).
            let mut s_t = 0.0;
            if t + 1 < t_len {
                std::mem::swap(&mut beta, &mut next);
                let e = &ws.emit[(t + 1) * np..(t + 2) * np];
                for ((w, &e), &b) in blocks_mut(&mut ws.wide[slack..slack + np])
                    .iter_mut()
                    .zip(blocks(e))
                    .zip(blocks(next))
                {
                    *w = mul(e, b);
                }
                self.pull_back(&ws.wide, beta);
                let top = max(beta);
                s_t = if top < UNDERFLOW {
                    self.backward_log_domain(&ws.log_b[(t + 1) * np..(t + 2) * np], next, beta)
                        .map_or(0.0, |lm| (lm - ws.shift[t + 1]).exp())
                } else {
                    scale(beta, 1.0 / top);
                    top
                };
            }
            let dot = dot(a, beta);
            let usable = dot > 0.0 && dot.is_finite();
            let total = s_t * dot;
            if usable && total > 0.0 && total.is_finite() {
                // ξ_t(i, i+k) = α̂_t(i) a_{i,i+k} w(i+k) / (s_t Σ α̂_t β̂_t).
                let k = wt / total;
                for (s, &a) in blocks_mut(weighted).iter_mut().zip(blocks(a)) {
                    *s = mul(a, splat(k));
                }
                for ((&o, d), xi) in self
                    .offsets
                    .iter()
                    .zip(self.diags.chunks_exact(np))
                    .zip(acc.xi.chunks_exact_mut(np))
                {
                    let at = (slack as isize + o) as usize;
                    let src = &ws.wide[at..at + np];
                    for (((x, &s), &d), &w) in blocks_mut(xi)
                        .iter_mut()
                        .zip(blocks(weighted))
                        .zip(blocks(d))
                        .zip(blocks(src))
                    {
                        *x = add(*x, mul(mul(s, d), w));
                    }
                }
            }
            // γ_t = α̂ β̂ / Σ α̂ β̂, or α̂ where the product vanishes.
            if usable {
                let inv = wt / dot;
                for ((g, &a), &b) in blocks_mut(g).iter_mut().zip(blocks(a)).zip(blocks(beta)) {
                    *g = mul(mul(a, b), splat(inv));
                }
            } else {
                for (g, &a) in g.iter_mut().zip(a) {
                    *g = a * wt;
                }
            }
            acc.add_gamma(x.frame(t), g, t == 0);
        }
        true
    }

    /// `β̂_t` in the log domain from `β̂_{t+1}` (`next`) when the scaled step underflows; returns the
    /// shift `lm` it was rescaled by (`None` when nothing is reachable).
    fn backward_log_domain(
        &self,
        log_b_next: &[f64],
        next: &[f64],
        beta: &mut [f64],
    ) -> Option<f64> {
        let (n, trans) = (self.n, self.hmm.trans());
        let lw: Vec<f64> = (0..n).map(|j| log_b_next[j] + next[j].ln()).collect();
        let mut lm = f64::NEG_INFINITY;
        for (i, b) in beta.iter_mut().enumerate().take(n) {
            let terms = trans[i * n..(i + 1) * n]
                .iter()
                .zip(&lw)
                .map(|(a, l)| a.ln() + l);
            let m = terms.clone().fold(f64::NEG_INFINITY, f64::max);
            *b = if m.is_finite() {
                m + terms.map(|v| (v - m).exp()).sum::<f64>().ln()
            } else {
                m
            };
            lm = lm.max(*b);
        }
        if !lm.is_finite() {
            beta.fill(0.0);
            return None;
        }
        for b in beta.iter_mut() {
            *b = if *b > f64::NEG_INFINITY {
                (*b - lm).exp()
            } else {
                0.0
            };
        }
        Some(lm)
    }
}

impl Accumulator {
    /// Adds one frame's weighted posteriors `g` (already multiplied by the sequence weight; `np` long).
    #[inline(always)]
    pub fn add_gamma(&mut self, o: &[f64], g: &[f64], first: bool) {
        if first {
            for (s, g) in self.start.iter_mut().zip(g) {
                *s += g;
            }
        }
        if self.moments.is_empty() {
            let (x, y) = (splat(o[0]), splat(o[1]));
            for (m, &g) in self.plane.iter_mut().zip(blocks(g)) {
                let (gx, gy) = (mul(g, x), mul(g, y));
                m.occ = add(m.occ, g);
                m.sx = add(m.sx, gx);
                m.sy = add(m.sy, gy);
                m.sxx = add(m.sxx, mul(gx, x));
                m.sxy = add(m.sxy, mul(gx, y));
                m.syy = add(m.syy, mul(gy, y));
            }
        } else {
            for (m, &g) in self.moments.iter_mut().zip(g) {
                if g > 0.0 {
                    m.add(o, g);
                }
            }
        }
    }

    /// Adds dense transition posteriors `Σ_t ξ_t` (`n x n`, already weighted).
    pub fn add_xi_dense(&mut self, k: &Kernel, xi: &[f64]) {
        let n = k.n;
        for (&o, acc) in k.offsets.iter().zip(self.xi.chunks_exact_mut(k.np)) {
            for (i, a) in acc.iter_mut().enumerate().take(n) {
                let j = i as isize + o;
                if (0..n as isize).contains(&j) {
                    *a += xi[i * n + j as usize];
                }
            }
        }
    }

    /// The start counts, dense transition counts and per-state moments of the real states.
    pub fn finish(self, k: &Kernel) -> (Vec<f64>, Vec<f64>, Vec<Moments>) {
        let n = k.n;
        let mut trans = vec![0.0; n * n];
        for (&o, acc) in k.offsets.iter().zip(self.xi.chunks_exact(k.np)) {
            for (i, &a) in acc.iter().enumerate().take(n) {
                let j = i as isize + o;
                if (0..n as isize).contains(&j) {
                    trans[i * n + j as usize] += a;
                }
            }
        }
        let moments = if self.moments.is_empty() {
            (0..n)
                .map(|j| {
                    let (m, i) = (&self.plane[j / LANES], j % LANES);
                    Moments {
                        occ: m.occ[i],
                        sum: vec![m.sx[i], m.sy[i]],
                        sum_sq: vec![m.sxx[i], 0.0, m.sxy[i], m.syy[i]],
                    }
                })
                .collect()
        } else {
            self.moments
        };
        (self.start[..n].to_vec(), trans, moments)
    }
}

#[cfg(test)]
mod tests {
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::super::inference::log_likelihood_log_domain;
    use super::super::train::accumulate_log_domain;
    use super::super::{HmmConfig, Topology};
    use super::*;

    /// Noisy curves in `d` dimensions, of different lengths.
    fn curves(rng: &mut ChaCha8Rng, d: usize, count: usize) -> Vec<Sequence> {
        (0..count)
            .map(|k| {
                let len = 25 + 7 * k;
                let data = (0..len)
                    .flat_map(|t| {
                        let a = 3.0 * t as f64 / len as f64;
                        (0..d)
                            .map(|c| 3.0 * (a + c as f64).sin() + rng.gen_range(-1.5..1.5))
                            .collect::<Vec<_>>()
                    })
                    .collect();
                Sequence::new(d, data).unwrap()
            })
            .collect()
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-9 * (1.0 + a.abs().max(b.abs()))
    }

    /// Every padding (3, 5, 10 states), band (jumps of 1 and 2, ergodic) and dimension (the 2-D layout and
    /// the general one), through the portable loops and the dispatched ones, against the exact log domain.
    #[test]
    fn statistics_and_scores_equal_the_log_domain_reference() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let (mut held_count, mut total) = (0, 0);
        for d in [2, 3] {
            let seqs = curves(&mut rng, d, 5);
            let weights = [1.0, 2.0, 0.5, 1.0, 3.0];
            for n_states in [3, 5, 10] {
                for topology in [
                    Topology::LeftToRight { max_jump: 1 },
                    Topology::LeftToRight { max_jump: 2 },
                    Topology::Ergodic,
                ] {
                    let cfg = HmmConfig {
                        n_states,
                        topology,
                        max_iter: 3,
                        tol: 0.0,
                        ..HmmConfig::default()
                    };
                    let (hmm, _) = cfg.fit(&seqs, &weights, &mut rng).unwrap();
                    let k = Kernel::new(&hmm);
                    let mut ws = Workspace::default();
                    let (mut fast, mut portable, mut exact) =
                        (k.accumulator(), k.accumulator(), k.accumulator());
                    let what = format!("{d}-D, {n_states} states, {topology:?}");
                    for (x, &w) in seqs.iter().zip(&weights) {
                        // Where the scaled pass loses a path (as the plain one would), e_step goes
                        // to the log domain; both kernels must say so alike.
                        let holds = super::super::inference::forward(&hmm, x).exact;
                        for (acc, fast_path) in [(&mut fast, true), (&mut portable, false)] {
                            let held = if fast_path {
                                k.accumulate(x, w, &mut ws, acc)
                            } else {
                                k.accumulate_any(x, w, &mut ws, acc)
                            };
                            assert_eq!(held, holds, "{what}");
                            if !held {
                                accumulate_log_domain(&k, &hmm, x, w, acc);
                            }
                        }
                        held_count += holds as usize;
                        total += 1;
                        accumulate_log_domain(&k, &hmm, x, w, &mut exact);
                        let want = log_likelihood_log_domain(&hmm, x);
                        for got in [k.log_likelihood(x), k.log_likelihood_any(x)] {
                            assert!(
                                close(got, want),
                                "{d}-D {n_states} {topology:?}: {got} vs {want}"
                            );
                        }
                    }
                    let what = format!("{d}-D, {n_states} states, {topology:?}");
                    assert!(
                        close(fast.ll, exact.ll),
                        "{what}: {} vs {}",
                        fast.ll,
                        exact.ll
                    );
                    assert_eq!(fast.ll, portable.ll, "{what}: the two builds differ");
                    let (s1, t1, m1) = fast.finish(&k);
                    let (s2, t2, m2) = exact.finish(&k);
                    let moments = |m: &[Moments]| -> Vec<f64> {
                        m.iter()
                            .flat_map(|m| {
                                std::iter::once(m.occ)
                                    .chain(m.sum.clone())
                                    .chain(m.sum_sq.clone())
                            })
                            .collect()
                    };
                    for (a, b) in s1
                        .iter()
                        .chain(&t1)
                        .chain(&moments(&m1))
                        .zip(s2.iter().chain(&t2).chain(&moments(&m2)))
                    {
                        assert!(close(*a, *b), "{what}: {a} vs {b}");
                    }
                }
            }
        }
        // Most sequences go through the scaled kernels (else this tests little).
        assert!(held_count * 10 >= total * 8, "{held_count} of {total}");
    }

    #[test]
    fn the_exponential_is_accurate_to_a_few_ulps_and_zero_far_below() {
        let mut worst = 0.0f64;
        for i in 0..=200_000 {
            let x = -708.0 * i as f64 / 200_000.0;
            let (got, want) = (exp_nonpositive(x), x.exp());
            worst = worst.max(((got - want) / want).abs());
        }
        assert!(worst < 4.0 * f64::EPSILON, "relative error {worst:e}");
        assert_eq!(exp_nonpositive(0.0), 1.0);
        assert_eq!(exp_nonpositive(-709.0), 0.0);
        assert_eq!(exp_nonpositive(f64::NEG_INFINITY), 0.0);
    }
}
