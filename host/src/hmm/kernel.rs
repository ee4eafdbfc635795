//! The hot loops of scoring and of Baum-Welch's E-step: four sequences at a time, one per vector lane.
//!
//! [`inference`](super::inference) holds the plain algorithms, one sequence at a time; this module runs the
//! same recursions (the scaled forward pass with a per-frame shift, the backward pass rescaled per frame)
//! on a batch of four sequences of similar length, each in its own lane of a `[f64; 4]` block. Every
//! operation is then lane-wise — emissions, the shift, `exp`, the transitions, the normalisation, the
//! statistics — with no shuffles or horizontal sums, and the four recursions' latencies overlap. A
//! per-sequence kernel with states in the lanes (tried first) halved the instructions but not the time: a
//! left-to-right model's transitions shift values across lanes, and the per-frame sums and maxima are
//! horizontal.
//!
//! Lanes differ only in where their sequence ends (a shorter one's lane idles, masked, until the batch
//! ends), in the rare frame whose mass underflows (that lane alone is redone in the log domain), and in
//! losing a path (a reachable state's share below f64's range): such a sequence is handed back to the
//! caller for the log domain, as before. The hot functions are compiled twice, for SSE2 and for AVX2
//! (chosen at run time); Rust never fuses a multiply and an add on its own, so both round alike.

use super::inference::{log_domain_from, UNDERFLOW};
use super::train::Moments;
use super::{GaussianHmm, Sequence};

/// Sequences per batch.
const LANES: usize = 4;
type Block = [f64; LANES];

// Lane-wise arithmetic on values: operands are loaded before results are stored, so each operation is one
// vector instruction without the compiler having to prove that blocks do not overlap.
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

/// Lane-wise `if mask { a } else { b }`.
#[inline(always)]
fn select(mask: [bool; LANES], a: Block, b: Block) -> Block {
    std::array::from_fn(|i| if mask[i] { a[i] } else { b[i] })
}

#[inline(always)]
fn max(a: Block, b: Block) -> Block {
    std::array::from_fn(|i| if b[i] > a[i] { b[i] } else { a[i] })
}

/// Whether the CPU can run the AVX2 build of the hot loops.
#[cfg(target_arch = "x86_64")]
#[inline]
fn avx2() -> bool {
    std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
}

/// A model compiled for the hot loops (it borrows the model for densities in other dimensions).
pub(crate) struct Kernel<'a> {
    hmm: &'a GaussianHmm,
    n: usize,
    /// The non-zero transitions `(i, j, a_ij)` (a left-to-right model has two per state).
    arcs: Vec<(usize, usize, f64)>,
    /// Per state, for 2-D observations: mean, precision factor `[u00, u10, u11]`, log-normaliser.
    plane: Vec<[f64; 6]>,
    /// Every state can be entered from some state, so once all are reachable they stay so.
    entered: bool,
}

/// Four sequences side by side: their frames transposed into lanes (zeros past a sequence's end).
struct Batch<'s> {
    seqs: [Option<&'s Sequence>; LANES],
    lens: [usize; LANES],
    t_max: usize,
    /// For 2-D: `(x, y)` per frame, one lane per sequence.
    xy: Vec<(Block, Block)>,
}

impl<'s> Batch<'s> {
    fn new(seqs: [Option<&'s Sequence>; LANES], two_d: bool, xy: &mut Vec<(Block, Block)>) -> Self {
        let lens = seqs.map(|s| s.map_or(0, |s| s.len()));
        let t_max = lens.into_iter().max().unwrap_or(0);
        let mut buf = std::mem::take(xy);
        buf.clear();
        if two_d {
            buf.resize(t_max, ([0.0; LANES], [0.0; LANES]));
            for (l, s) in seqs.iter().enumerate() {
                if let Some(s) = s {
                    for (t, f) in s.frames().enumerate() {
                        buf[t].0[l] = f[0];
                        buf[t].1[l] = f[1];
                    }
                }
            }
        }
        Batch {
            seqs,
            lens,
            t_max,
            xy: buf,
        }
    }

    /// Which lanes hold a frame at `t`.
    #[inline(always)]
    fn active(&self, t: usize) -> [bool; LANES] {
        self.lens.map(|len| t < len)
    }
}

/// Buffers reused from one batch to the next.
#[derive(Default)]
pub(crate) struct Workspace {
    log_b: Vec<Block>,
    emit: Vec<Block>,
    alpha: Vec<Block>,
    /// The shift `m_t` of each frame.
    shift: Vec<Block>,
    rows: Vec<Block>,
    xy: Vec<(Block, Block)>,
}

/// Expected sufficient statistics, summed lane by lane (lanes are added up at the end).
pub(crate) struct Accumulator {
    start: Vec<Block>,
    /// `Σ ξ` per arc.
    xi: Vec<Block>,
    /// For 2-D, per state: occupancy, `Σ γx`, `Σ γy`, `Σ γx²`, `Σ γxy`, `Σ γy²`.
    plane: Vec<[Block; 6]>,
    /// Other dimensions: one set of moments per state.
    moments: Vec<Moments>,
    /// Weighted log-likelihood, frames and sequence weight.
    pub ll: f64,
    pub frames: f64,
    pub weight: f64,
}

/// A sum of per-frame log-scales `m_t + ln c_t` per lane, taking a logarithm only every few hundred frames.
#[derive(Clone, Copy)]
struct LogScale {
    shifts: Block,
    logs: Block,
    product: Block,
}

impl LogScale {
    fn new() -> Self {
        LogScale {
            shifts: splat(0.0),
            logs: splat(0.0),
            product: splat(1.0),
        }
    }

    /// Adds `m + ln c` (each `c` in `[1e-200, n]`) in the lanes that are active.
    #[inline(always)]
    fn add(&mut self, m: Block, c: Block, active: [bool; LANES]) {
        self.shifts = add(self.shifts, select(active, m, splat(0.0)));
        self.product = mul(self.product, select(active, c, splat(1.0)));
        for l in 0..LANES {
            // Kept within 1e±100, so the next factor cannot take it out of range.
            if !(1e-100..=1e100).contains(&self.product[l]) {
                self.logs[l] += self.product[l].ln();
                self.product[l] = 1.0;
            }
        }
    }

    fn value(&self, l: usize) -> f64 {
        self.shifts[l] + self.logs[l] + self.product[l].ln()
    }
}

/// Which states can be occupied at the current frame (structurally, the same in every lane).
struct Reach {
    now: Vec<bool>,
    next: Vec<bool>,
    all: bool,
}

impl Reach {
    fn new(k: &Kernel) -> Self {
        let now: Vec<bool> = k.hmm.start().iter().map(|&p| p > 0.0).collect();
        let all = k.entered && now.iter().all(|&r| r);
        Reach {
            next: vec![false; k.n],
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
        for &(i, j, _) in &k.arcs {
            self.next[j] |= self.now[i];
        }
        std::mem::swap(&mut self.now, &mut self.next);
        self.all = k.entered && self.now.iter().all(|&r| r);
    }

    /// Sets the log-densities of states that cannot be occupied to `−∞`, so that they neither set the
    /// frame's shift nor feed the backward pass.
    #[inline(always)]
    fn mask(&self, log_b: &mut [Block]) {
        if !self.all {
            for (l, &r) in log_b.iter_mut().zip(&self.now) {
                if !r {
                    *l = splat(f64::NEG_INFINITY);
                }
            }
        }
    }

    /// Per lane: a reachable state whose forward variable is exactly 0 (its paths were lost to underflow).
    #[inline(always)]
    fn lost(&self, alpha: &[Block]) -> [bool; LANES] {
        let mut zero = [false; LANES];
        for (a, &r) in alpha.iter().zip(&self.now) {
            if r || self.all {
                zero = std::array::from_fn(|l| zero[l] | (a[l] == 0.0));
            }
        }
        zero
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
        let trans = hmm.trans();
        let arcs = (0..n)
            .flat_map(|i| (0..n).map(move |j| (i, j)))
            .filter(|&(i, j)| trans[i * n + j] > 0.0)
            .map(|(i, j)| (i, j, trans[i * n + j]))
            .collect();
        let plane = if hmm.dim() == 2 {
            hmm.states()
                .iter()
                .map(|g| {
                    let u = g.prec_chol();
                    [g.mean()[0], g.mean()[1], u[0], u[2], u[3], g.log_norm()]
                })
                .collect()
        } else {
            Vec::new()
        };
        let entered = (0..n).all(|j| (0..n).any(|i| trans[i * n + j] > 0.0));
        Kernel {
            hmm,
            n,
            arcs,
            plane,
            entered,
        }
    }

    /// The log-density of every state at frame `t` of each lane (0 past a lane's end).
    #[inline(always)]
    fn emissions(&self, batch: &Batch, t: usize, out: &mut [Block]) {
        if self.plane.is_empty() {
            for (g, l) in self.hmm.states().iter().zip(out.iter_mut()) {
                *l = std::array::from_fn(|lane| match batch.seqs[lane] {
                    Some(s) if t < s.len() => g.log_density(s.frame(t)),
                    _ => 0.0,
                });
            }
            return;
        }
        let (x, y) = batch.xy[t];
        for (p, l) in self.plane.iter().zip(out.iter_mut()) {
            *l = std::array::from_fn(|i| {
                let (a, b) = (x[i] - p[0], y[i] - p[1]);
                let (v0, v1) = (p[2] * a, p[3] * a + p[4] * b);
                let v = p[5] - 0.5 * (v0 * v0 + v1 * v1);
                // The floor of `Gaussian::log_density`.
                if v < -1e300 {
                    -1e300
                } else {
                    v
                }
            });
        }
    }

    /// `pred_j = Σ_i alpha_i a_ij`.
    #[inline(always)]
    fn predict(&self, alpha: &[Block], pred: &mut [Block]) {
        pred.fill(splat(0.0));
        for &(i, j, a) in &self.arcs {
            pred[j] = add(pred[j], mul(alpha[i], splat(a)));
        }
    }

    /// `out_i = Σ_j a_ij w_j` (the backward step).
    #[inline(always)]
    fn pull_back(&self, w: &[Block], out: &mut [Block]) {
        out.fill(splat(0.0));
        for &(i, j, a) in &self.arcs {
            out[i] = add(out[i], mul(splat(a), w[j]));
        }
    }

    /// One forward frame: from `pred` and the log-densities, the emissions shifted by their per-lane
    /// maximum `m` into `emit` and the normalised `alpha`; returns `(m, c)` with
    /// `log P(o_t | o_<t) = m + ln c` per lane. A lane whose mass underflows is redone in the log domain.
    #[inline(always)]
    fn step(
        &self,
        pred: &[Block],
        log_b: &[Block],
        emit: &mut [Block],
        alpha: &mut [Block],
    ) -> (Block, Block) {
        let mut m = splat(f64::NEG_INFINITY);
        for &l in log_b {
            m = max(m, l);
        }
        let mut c = splat(0.0);
        for (((a, &p), e), &l) in alpha.iter_mut().zip(pred).zip(emit.iter_mut()).zip(log_b) {
            *e = std::array::from_fn(|i| {
                let d = l[i] - m[i];
                exp_nonpositive(if d < 0.0 { d } else { 0.0 })
            });
            *a = mul(p, *e);
            c = add(c, *a);
        }
        for lane in 0..LANES {
            if c[lane] < UNDERFLOW {
                (m[lane], c[lane]) = redo_in_log_domain(lane, pred, log_b, emit, alpha);
            }
        }
        let inv: Block = std::array::from_fn(|i| 1.0 / c[i]);
        for a in alpha.iter_mut() {
            *a = mul(*a, inv);
        }
        (m, c)
    }

    /// Per-sequence `log P(x | λ)` (exact: a sequence that loses a path goes on in the log domain from
    /// the last frame that held every path). An empty sequence has likelihood 1.
    pub fn log_likelihoods(&self, xs: &[&Sequence]) -> Vec<f64> {
        #[cfg(target_arch = "x86_64")]
        if avx2() {
            // SAFETY: the CPU has the features (checked just now).
            return unsafe { self.log_likelihoods_avx2(xs) };
        }
        self.log_likelihoods_any(xs)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn log_likelihoods_avx2(&self, xs: &[&Sequence]) -> Vec<f64> {
        self.log_likelihoods_any(xs)
    }

    #[inline(always)]
    fn log_likelihoods_any(&self, xs: &[&Sequence]) -> Vec<f64> {
        let mut out = vec![0.0; xs.len()];
        let mut ws = Workspace::default();
        for group in by_length(xs.len(), |k| xs[k].len()).chunks(LANES) {
            let seqs = std::array::from_fn(|l| group.get(l).map(|&k| xs[k]));
            let batch = Batch::new(seqs, !self.plane.is_empty(), &mut ws.xy);
            let lls = self.score_batch(&batch, &mut ws);
            for (&k, ll) in group.iter().zip(lls) {
                out[k] = ll;
            }
            ws.xy = batch.xy;
        }
        out
    }

    #[inline(always)]
    fn score_batch(&self, batch: &Batch, ws: &mut Workspace) -> [f64; LANES] {
        let n = self.n;
        ws.rows.clear();
        ws.rows.resize(5 * n, splat(0.0));
        let (alpha, rest) = ws.rows.split_at_mut(n);
        let (prev, rest) = rest.split_at_mut(n);
        let (pred, rest) = rest.split_at_mut(n);
        let (log_b, emit) = rest.split_at_mut(n);
        for (p, &s) in pred.iter_mut().zip(self.hmm.start()) {
            *p = splat(s);
        }
        let mut reach = Reach::new(self);
        let mut ll = LogScale::new();
        // Where a lane lost a path: the frame and ln α of the frame before.
        let mut lost: [Option<(usize, Option<Vec<f64>>)>; LANES] = Default::default();
        for t in 0..batch.t_max {
            if t > 0 {
                self.predict(alpha, pred);
                reach.advance(self);
            }
            self.emissions(batch, t, log_b);
            reach.mask(log_b);
            prev.copy_from_slice(alpha);
            let ll_prev = ll;
            let (m, c) = self.step(pred, log_b, emit, alpha);
            let active = batch.active(t);
            ll.add(m, c, active);
            let zero = reach.lost(alpha);
            for l in 0..LANES {
                if active[l] && zero[l] && lost[l].is_none() {
                    // ln α_{t−1} = ln α̂ + the log-likelihood so far.
                    let base = ll_prev.value(l);
                    let from = (t > 0).then(|| prev.iter().map(|a| a[l].ln() + base).collect());
                    lost[l] = Some((t, from));
                }
            }
        }
        std::array::from_fn(|l| match (&batch.seqs[l], lost[l].take()) {
            (Some(x), Some((t, from))) => log_domain_from(self.hmm, x, t, from),
            (Some(x), None) if !x.is_empty() => ll.value(l),
            _ => 0.0,
        })
    }

    /// A fresh accumulator for this model's statistics.
    pub fn accumulator(&self) -> Accumulator {
        let d = self.hmm.dim();
        Accumulator {
            start: vec![splat(0.0); self.n],
            xi: vec![splat(0.0); self.arcs.len()],
            plane: vec![[splat(0.0); 6]; if d == 2 { self.n } else { 0 }],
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

    /// Adds the weighted expected statistics of every sequence with a positive weight to `acc`: the
    /// forward pass, then the backward pass with `γ` and `Σ ξ` gathered in the same sweep. Returns the
    /// sequences that the scaled pass cannot hold (nothing of them is added): the caller does those in the
    /// log domain.
    pub fn accumulate(
        &self,
        seqs: &[Sequence],
        weights: &[f64],
        ws: &mut Workspace,
        acc: &mut Accumulator,
    ) -> Vec<usize> {
        #[cfg(target_arch = "x86_64")]
        if avx2() {
            // SAFETY: the CPU has the features (checked just now).
            return unsafe { self.accumulate_avx2(seqs, weights, ws, acc) };
        }
        self.accumulate_any(seqs, weights, ws, acc)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn accumulate_avx2(
        &self,
        seqs: &[Sequence],
        weights: &[f64],
        ws: &mut Workspace,
        acc: &mut Accumulator,
    ) -> Vec<usize> {
        self.accumulate_any(seqs, weights, ws, acc)
    }

    #[inline(always)]
    fn accumulate_any(
        &self,
        seqs: &[Sequence],
        weights: &[f64],
        ws: &mut Workspace,
        acc: &mut Accumulator,
    ) -> Vec<usize> {
        let used: Vec<usize> = (0..seqs.len())
            .filter(|&k| weights[k] > 0.0 && !seqs[k].is_empty())
            .collect();
        let order = by_length(used.len(), |k| seqs[used[k]].len());
        let mut lost_seqs = Vec::new();
        for group in order.chunks(LANES) {
            let idx: [Option<usize>; LANES] =
                std::array::from_fn(|l| group.get(l).map(|&k| used[k]));
            let batch = Batch::new(
                idx.map(|k| k.map(|k| &seqs[k])),
                !self.plane.is_empty(),
                &mut ws.xy,
            );
            let (lost, ll) = self.forward_batch(&batch, ws);
            let mut wts = [0.0; LANES];
            for l in 0..LANES {
                if let Some(k) = idx[l] {
                    if lost[l] {
                        lost_seqs.push(k);
                    } else {
                        wts[l] = weights[k];
                        acc.ll += weights[k] * ll[l];
                        acc.frames += weights[k] * seqs[k].len() as f64;
                        acc.weight += weights[k];
                    }
                }
            }
            if wts.iter().any(|&w| w > 0.0) {
                self.backward_batch(&batch, wts, ws, acc);
            }
            ws.xy = batch.xy;
        }
        lost_seqs.sort_unstable();
        lost_seqs
    }

    /// The scaled forward pass of a batch into `ws`: per lane, whether it lost a path, and its
    /// log-likelihood.
    #[inline(always)]
    fn forward_batch(&self, batch: &Batch, ws: &mut Workspace) -> ([bool; LANES], Block) {
        let n = self.n;
        let t_max = batch.t_max;
        for v in [&mut ws.log_b, &mut ws.emit, &mut ws.alpha] {
            v.clear();
            v.resize(t_max * n, splat(0.0));
        }
        ws.shift.clear();
        ws.shift.resize(t_max, splat(0.0));
        ws.rows.clear();
        ws.rows.resize(4 * n, splat(0.0));
        let pred = &mut ws.rows[..n];
        for (p, &s) in pred.iter_mut().zip(self.hmm.start()) {
            *p = splat(s);
        }
        let mut reach = Reach::new(self);
        let mut ll = LogScale::new();
        let mut lost = [false; LANES];
        for t in 0..t_max {
            let (done, now) = ws.alpha.split_at_mut(t * n);
            if t > 0 {
                self.predict(&done[(t - 1) * n..], pred);
                reach.advance(self);
            }
            let log_b = &mut ws.log_b[t * n..(t + 1) * n];
            let alpha = &mut now[..n];
            self.emissions(batch, t, log_b);
            reach.mask(log_b);
            let (m, c) = self.step(pred, log_b, &mut ws.emit[t * n..(t + 1) * n], alpha);
            ws.shift[t] = m;
            let active = batch.active(t);
            ll.add(m, c, active);
            let zero = reach.lost(alpha);
            lost = std::array::from_fn(|l| lost[l] | (active[l] & zero[l]));
        }
        (lost, std::array::from_fn(|l| ll.value(l)))
    }

    /// The backward pass of a batch whose forward pass is in `ws`, adding `γ` and `Σ ξ` of the lanes with
    /// a positive weight in `wts`.
    #[inline(always)]
    fn backward_batch(&self, batch: &Batch, wts: Block, ws: &mut Workspace, acc: &mut Accumulator) {
        let n = self.n;
        let (mut beta, rest) = ws.rows.split_at_mut(n);
        let (mut next, rest) = rest.split_at_mut(n);
        let (w, g) = rest.split_at_mut(n);
        beta.fill(splat(1.0));
        for t in (0..batch.t_max).rev() {
            let a = &ws.alpha[t * n..(t + 1) * n];
            // Lanes with a transition t → t+1, and lanes with a frame t.
            let has_next = batch.lens.map(|len| t + 1 < len);
            let has_now = batch.active(t);
            // s_t, the factor β̂_t was divided by.
            let mut s_t = splat(0.0);
            if t + 1 < batch.t_max {
                std::mem::swap(&mut beta, &mut next);
                let e = &ws.emit[(t + 1) * n..(t + 2) * n];
                for ((w, &e), &b) in w.iter_mut().zip(e).zip(next.iter()) {
                    *w = mul(e, b);
                }
                self.pull_back(w, beta);
                let mut top = splat(0.0);
                for &b in beta.iter() {
                    top = max(top, b);
                }
                let mut inv = splat(1.0);
                for l in 0..LANES {
                    if has_next[l] && top[l] < UNDERFLOW {
                        let log_b = &ws.log_b[(t + 1) * n..(t + 2) * n];
                        s_t[l] = self
                            .backward_lane_log_domain(l, log_b, next, beta)
                            .map_or(0.0, |lm| (lm - ws.shift[t + 1][l]).exp());
                    } else if top[l] > 0.0 {
                        s_t[l] = top[l];
                        inv[l] = 1.0 / top[l];
                    }
                }
                for b in beta.iter_mut() {
                    // A lane whose sequence ends at or before t+1 starts its backward pass here: β = 1.
                    *b = select(has_next, mul(*b, inv), splat(1.0));
                }
            }
            let mut dot = splat(0.0);
            for (&a, &b) in a.iter().zip(beta.iter()) {
                dot = add(dot, mul(a, b));
            }
            let usable = dot.map(|d| d > 0.0 && d.is_finite());
            let kx: Block = std::array::from_fn(|l| {
                let total = s_t[l] * dot[l];
                if has_next[l] && usable[l] && total > 0.0 && total.is_finite() {
                    wts[l] / total
                } else {
                    0.0
                }
            });
            if kx.iter().any(|&k| k != 0.0) {
                // ξ_t(i, j) = α̂_t(i) a_ij e_{t+1}(j) β̂_{t+1}(j) / (s_t Σ α̂_t β̂_t).
                for (xi, &(i, j, p)) in acc.xi.iter_mut().zip(&self.arcs) {
                    *xi = add(*xi, mul(mul(a[i], kx), mul(splat(p), w[j])));
                }
            }
            // γ_t = α̂ β̂ / Σ α̂ β̂, or α̂ where the product vanishes.
            let kg: Block = std::array::from_fn(|l| match (has_now[l], usable[l]) {
                (false, _) => 0.0,
                (true, true) => wts[l] / dot[l],
                (true, false) => wts[l],
            });
            for ((g, &a), &b) in g.iter_mut().zip(a).zip(beta.iter()) {
                *g = mul(mul(a, select(usable, b, splat(1.0))), kg);
            }
            acc.add_gamma(batch, t, g);
        }
    }

    /// `β̂_t` of one lane in the log domain from `β̂_{t+1}` (`next`) when the scaled step underflows;
    /// returns the shift `lm` it was rescaled by (`None` when nothing is reachable).
    fn backward_lane_log_domain(
        &self,
        lane: usize,
        log_b_next: &[Block],
        next: &[Block],
        beta: &mut [Block],
    ) -> Option<f64> {
        let (n, trans) = (self.n, self.hmm.trans());
        let lw: Vec<f64> = (0..n)
            .map(|j| log_b_next[j][lane] + next[j][lane].ln())
            .collect();
        let mut lm = f64::NEG_INFINITY;
        for (i, b) in beta.iter_mut().enumerate() {
            let terms = trans[i * n..(i + 1) * n]
                .iter()
                .zip(&lw)
                .map(|(a, l)| a.ln() + l);
            let m = terms.clone().fold(f64::NEG_INFINITY, f64::max);
            b[lane] = if m.is_finite() {
                m + terms.map(|v| (v - m).exp()).sum::<f64>().ln()
            } else {
                m
            };
            lm = lm.max(b[lane]);
        }
        if !lm.is_finite() {
            beta.iter_mut().for_each(|b| b[lane] = 0.0);
            return None;
        }
        for b in beta.iter_mut() {
            b[lane] = if b[lane] > f64::NEG_INFINITY {
                (b[lane] - lm).exp()
            } else {
                0.0
            };
        }
        Some(lm)
    }
}

/// The log-domain redo of one lane's forward frame whose scaled mass underflowed; returns its `(m, c)`.
#[cold]
fn redo_in_log_domain(
    lane: usize,
    pred: &[Block],
    log_b: &[Block],
    emit: &mut [Block],
    alpha: &mut [Block],
) -> (f64, f64) {
    let mut lm = f64::NEG_INFINITY;
    for (a, (p, l)) in alpha.iter_mut().zip(pred.iter().zip(log_b)) {
        a[lane] = if p[lane] > 0.0 {
            p[lane].ln() + l[lane]
        } else {
            f64::NEG_INFINITY
        };
        lm = lm.max(a[lane]);
    }
    if lm == f64::NEG_INFINITY {
        // Nothing can be occupied (an idle lane's leftovers): keep the lane finite.
        alpha.iter_mut().for_each(|a| a[lane] = 0.0);
        return (0.0, 1.0);
    }
    let mut c = 0.0;
    for a in alpha.iter_mut() {
        a[lane] = (a[lane] - lm).exp();
        c += a[lane];
    }
    for (e, l) in emit.iter_mut().zip(log_b) {
        let d = l[lane] - lm;
        e[lane] = if d < 0.0 { d.exp() } else { 1.0 };
    }
    (lm, c)
}

/// The indices `0..count` ordered by length, so that a batch's sequences end close together.
fn by_length(count: usize, len: impl Fn(usize) -> usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..count).collect();
    order.sort_by_key(|&k| len(k));
    order
}

impl Accumulator {
    /// Adds one frame's weighted posteriors (`g[j]`, one lane per sequence of the batch).
    #[inline(always)]
    fn add_gamma(&mut self, batch: &Batch, t: usize, g: &[Block]) {
        if t == 0 {
            for (s, &g) in self.start.iter_mut().zip(g) {
                *s = add(*s, g);
            }
        }
        if self.moments.is_empty() {
            let (x, y) = batch.xy[t];
            for (m, &g) in self.plane.iter_mut().zip(g) {
                let (gx, gy) = (mul(g, x), mul(g, y));
                m[0] = add(m[0], g);
                m[1] = add(m[1], gx);
                m[2] = add(m[2], gy);
                m[3] = add(m[3], mul(gx, x));
                m[4] = add(m[4], mul(gx, y));
                m[5] = add(m[5], mul(gy, y));
            }
        } else {
            for (m, g) in self.moments.iter_mut().zip(g) {
                for (lane, s) in batch.seqs.iter().enumerate() {
                    if let Some(s) = s {
                        if t < s.len() && g[lane] > 0.0 {
                            m.add(s.frame(t), g[lane]);
                        }
                    }
                }
            }
        }
    }

    /// Adds one sequence's posteriors computed elsewhere: `gamma` (`T x n`) and `Σ_t ξ_t` (`n x n`), both
    /// to be multiplied by `wt`.
    pub fn add_posteriors(&mut self, k: &Kernel, x: &Sequence, gamma: &[f64], xi: &[f64], wt: f64) {
        let n = k.n;
        for (s, g) in self.start.iter_mut().zip(&gamma[..n]) {
            s[0] += wt * g;
        }
        for (t, o) in x.frames().enumerate() {
            for j in 0..n {
                let g = wt * gamma[t * n + j];
                if self.moments.is_empty() {
                    let m = &mut self.plane[j];
                    let (x, y) = (o[0], o[1]);
                    for (c, v) in [1.0, x, y, x * x, x * y, y * y].into_iter().enumerate() {
                        m[c][0] += g * v;
                    }
                } else if g > 0.0 {
                    self.moments[j].add(o, g);
                }
            }
        }
        for (acc, &(i, j, _)) in self.xi.iter_mut().zip(&k.arcs) {
            acc[0] += wt * xi[i * n + j];
        }
    }

    /// The start counts, dense transition counts and per-state moments, the lanes added up.
    pub fn finish(self, k: &Kernel) -> (Vec<f64>, Vec<f64>, Vec<Moments>) {
        let n = k.n;
        let sum = |b: &Block| b.iter().sum::<f64>();
        let mut trans = vec![0.0; n * n];
        for (acc, &(i, j, _)) in self.xi.iter().zip(&k.arcs) {
            trans[i * n + j] = sum(acc);
        }
        let moments = if self.moments.is_empty() {
            self.plane
                .iter()
                .map(|m| Moments {
                    occ: sum(&m[0]),
                    sum: vec![sum(&m[1]), sum(&m[2])],
                    sum_sq: vec![sum(&m[3]), 0.0, sum(&m[4]), sum(&m[5])],
                })
                .collect()
        } else {
            self.moments
        };
        (self.start.iter().map(sum).collect(), trans, moments)
    }
}

#[cfg(test)]
mod tests {
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::super::inference::{forward, log_likelihood_log_domain};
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
            // Six sequences of different lengths: a full batch, a ragged one, and one left out.
            let seqs = curves(&mut rng, d, 6);
            let weights = [1.0, 2.0, 0.5, 1.0, 3.0, 0.0];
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
                    let what = format!("{d}-D, {n_states} states, {topology:?}");
                    let mut ws = Workspace::default();
                    let (mut fast, mut portable, mut exact) =
                        (k.accumulator(), k.accumulator(), k.accumulator());
                    // Where the scaled pass loses a path (as the plain one would), e_step goes to the
                    // log domain; both builds must say so alike.
                    let holds: Vec<usize> = (0..seqs.len())
                        .filter(|&i| weights[i] > 0.0 && !forward(&hmm, &seqs[i]).exact)
                        .collect();
                    let lost = k.accumulate(&seqs, &weights, &mut ws, &mut fast);
                    assert_eq!(lost, holds, "{what}");
                    assert_eq!(
                        k.accumulate_any(&seqs, &weights, &mut ws, &mut portable),
                        lost
                    );
                    for &i in &lost {
                        accumulate_log_domain(&k, &hmm, &seqs[i], weights[i], &mut fast);
                        accumulate_log_domain(&k, &hmm, &seqs[i], weights[i], &mut portable);
                    }
                    for (x, &w) in seqs.iter().zip(&weights) {
                        if w > 0.0 {
                            accumulate_log_domain(&k, &hmm, x, w, &mut exact);
                        }
                    }
                    let used = weights.iter().filter(|&&w| w > 0.0).count();
                    held_count += used - lost.len();
                    total += used;
                    let refs: Vec<&Sequence> = seqs.iter().collect();
                    let (got, got_any) = (k.log_likelihoods(&refs), k.log_likelihoods_any(&refs));
                    for (x, (a, b)) in seqs.iter().zip(got.iter().zip(&got_any)) {
                        let want = log_likelihood_log_domain(&hmm, x);
                        assert!(close(*a, want), "{what}: {a} vs {want}");
                        assert_eq!(a, b, "{what}: the two builds differ");
                    }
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
    fn empty_and_one_frame_sequences_batch_with_long_ones() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let long = curves(&mut rng, 2, 3);
        let cfg = HmmConfig {
            n_states: 4,
            max_iter: 2,
            ..HmmConfig::default()
        };
        let (hmm, _) = cfg.fit(&long, &[1.0; 3], &mut rng).unwrap();
        let empty = Sequence::new(2, Vec::new()).unwrap();
        let one = Sequence::new(2, vec![0.5, -0.5]).unwrap();
        let seqs = vec![
            long[0].clone(),
            empty.clone(),
            one.clone(),
            long[2].clone(),
            one,
            empty,
        ];
        let refs: Vec<&Sequence> = seqs.iter().collect();
        let k = Kernel::new(&hmm);
        for (x, got) in seqs.iter().zip(k.log_likelihoods(&refs)) {
            let want = log_likelihood_log_domain(&hmm, x);
            assert!(close(got, want), "{} frames: {got} vs {want}", x.len());
        }
        // Statistics: the empty sequences add nothing, the others what the log domain says.
        let weights = [1.0; 6];
        let (mut fast, mut exact) = (k.accumulator(), k.accumulator());
        let lost = k.accumulate(&seqs, &weights, &mut Workspace::default(), &mut fast);
        for &i in &lost {
            accumulate_log_domain(&k, &hmm, &seqs[i], 1.0, &mut fast);
        }
        for x in seqs.iter().filter(|x| !x.is_empty()) {
            accumulate_log_domain(&k, &hmm, x, 1.0, &mut exact);
        }
        assert_eq!(fast.frames, exact.frames);
        assert!(close(fast.ll, exact.ll), "{} vs {}", fast.ll, exact.ll);
        let (s1, t1, m1) = fast.finish(&k);
        let (s2, t2, m2) = exact.finish(&k);
        for (a, b) in s1.iter().chain(&t1).zip(s2.iter().chain(&t2)) {
            assert!(close(*a, *b), "{a} vs {b}");
        }
        for (a, b) in m1.iter().zip(&m2) {
            assert!(close(a.occ, b.occ) && close(a.sum_sq[3], b.sum_sq[3]));
        }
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
