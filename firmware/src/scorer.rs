//! The streaming scorer: the forward variables of every loaded model, updated frame by frame.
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

use marionette_protocol::table::{ModelTable, ModelView, MAX_MODELS, MAX_STATES};
use marionette_protocol::{Ranking, Score, MAX_DIM, MAX_NAME};

use crate::math::{exp, ln};

/// Below this the scale `c_t` is too small to trust in f32: the frame is redone in the log domain.
pub const MIN_SCALE: f32 = 1e-10;
/// Below this share of the best density the mixed step may miss terms that underflowed in `pred_j`.
const MIN_MIXED_LOG: f32 = -69.0; // ln 1e-30
/// Largest quadratic form used; keeps log-densities finite for huge (finite) features.
const MAX_QUADRATIC: f32 = 1e30;

/// The forward state of one model: RAM per model is `4 * (MAX_STATES + 1)` bytes.
#[derive(Debug, Clone, Copy)]
pub struct Forward {
    alpha: [f32; MAX_STATES],
    log_likelihood: f32,
}

impl Forward {
    /// A state before any frame.
    pub const fn new() -> Self {
        Self {
            alpha: [0.0; MAX_STATES],
            log_likelihood: 0.0,
        }
    }

    /// The normalised forward variables (sum 1 after a scaled step).
    pub fn alpha(&self) -> &[f32; MAX_STATES] {
        &self.alpha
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

/// `log b_j(x)` for every state into `out[..n]`.
#[inline(always)]
fn log_densities(m: &ModelView<'_>, x: &[f32], out: &mut [f32; MAX_STATES]) -> usize {
    let n = m.n_states.min(MAX_STATES);
    let d = m.dim.min(x.len()).min(MAX_DIM);
    let p = d * (d + 1) / 2;
    let stride = m.dim * (m.dim + 1) / 2;
    let mut diff = [0f32; MAX_DIM];
    for (j, o) in out.iter_mut().enumerate().take(n) {
        let mu = m.means.slice(j * m.dim, d);
        for (k, (dk, mk)) in diff.iter_mut().zip(mu.iter()).enumerate() {
            *dk = x[k] - mk;
        }
        let mut u = m.chol.slice(j * stride, p).iter();
        let mut q = 0.0;
        for r in 0..d {
            let mut z = 0.0;
            for &dc in &diff[..=r] {
                z += u.next().unwrap_or(0.0) * dc;
            }
            q += z * z;
        }
        // Also catches NaN (0 * inf when a huge feature overflows).
        if q.is_nan() || q > MAX_QUADRATIC {
            q = MAX_QUADRATIC;
        }
        *o = m.log_norm.get(j) - 0.5 * q;
    }
    n
}

/// ln(sum exp(v)) of finite-or-minus-infinity values; `-inf` when all are.
fn log_sum_exp(v: &[f32]) -> f32 {
    let m = v.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    if m == f32::NEG_INFINITY {
        return m;
    }
    m + ln(v.iter().map(|&x| exp(x - m)).sum())
}

/// The frame in the log domain, for when the scaled step underflows.
fn log_domain_step(
    m: &ModelView<'_>,
    f: &mut Forward,
    logb: &[f32; MAX_STATES],
    n: usize,
    first: bool,
) {
    let mut la = [f32::NEG_INFINITY; MAX_STATES];
    let mut terms = [f32::NEG_INFINITY; MAX_STATES];
    for j in 0..n {
        let prior = if first {
            m.log_init.get(j)
        } else {
            for (i, t) in terms.iter_mut().enumerate().take(n) {
                let a = f.alpha[i];
                *t = if a > 0.0 {
                    ln(a) + m.log_trans.get(i * n + j)
                } else {
                    f32::NEG_INFINITY
                };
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
    for (a, l) in f.alpha.iter_mut().zip(&la).take(n) {
        *a = exp(l - total);
    }
    f.log_likelihood += total;
}

/// One frame of the scaled forward recursion for one model; `first` for the demo's first frame.
pub fn forward_step(m: &ModelView<'_>, f: &mut Forward, x: &[f32], first: bool) {
    let mut logb = [0f32; MAX_STATES];
    let n = log_densities(m, x, &mut logb);
    let top = logb[..n].iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let mut next = [0f32; MAX_STATES];
    if first {
        for (j, v) in next.iter_mut().enumerate().take(n) {
            *v = exp(m.log_init.get(j));
        }
    } else {
        for i in 0..n {
            let ai = f.alpha[i];
            if ai == 0.0 {
                continue;
            }
            for (v, a) in next.iter_mut().zip(m.trans.slice(i * n, n).iter()) {
                *v += ai * a;
            }
        }
    }
    let mut c = 0.0;
    let mut scaled = [0f32; MAX_STATES];
    for ((s, v), &lb) in scaled.iter_mut().zip(&next).zip(&logb).take(n) {
        *s = v * exp(lb - top);
        c += *s;
    }
    if c >= MIN_SCALE {
        let inv = 1.0 / c;
        for (a, v) in f.alpha.iter_mut().zip(&scaled).take(n) {
            *a = v * inv;
        }
        f.log_likelihood += ln(c) + top;
        return;
    }
    // Mixed step: predictions stay linear (they sum to 1), densities go through the log domain.
    let mut la = [f32::NEG_INFINITY; MAX_STATES];
    for ((l, &v), &lb) in la.iter_mut().zip(&next).zip(&logb).take(n) {
        if v > 0.0 {
            *l = ln(v) + (lb - top);
        }
    }
    let total = log_sum_exp(&la[..n]);
    if total >= MIN_MIXED_LOG {
        for (a, l) in f.alpha.iter_mut().zip(&la).take(n) {
            *a = exp(l - total);
        }
        f.log_likelihood += total + top;
    } else {
        log_domain_step(m, f, &logb, n, first);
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

/// The forward states of every model of a table, for one demonstration at a time.
pub struct Scorer {
    models: [Forward; MAX_MODELS],
    count: usize,
    frames: u32,
}

impl Default for Scorer {
    fn default() -> Self {
        Self::new()
    }
}

impl Scorer {
    /// A scorer with no demonstration.
    pub const fn new() -> Self {
        Self {
            models: [Forward::new(); MAX_MODELS],
            count: 0,
            frames: 0,
        }
    }

    /// Starts a demonstration against the models of `table`.
    pub fn begin(&mut self, table: &ModelTable<'_>) {
        self.count = table.len().min(MAX_MODELS);
        self.frames = 0;
        self.models = [Forward::new(); MAX_MODELS];
    }

    /// Scores one frame (`x` has the models' dimension) against every model.
    pub fn push(&mut self, table: &ModelTable<'_>, x: &[f32]) {
        let first = self.frames == 0;
        for (i, f) in self.models.iter_mut().enumerate().take(self.count) {
            if let Some(m) = table.model(i) {
                forward_step(&m, f, x, first);
            }
        }
        self.frames = self.frames.saturating_add(1);
    }

    /// Frames scored since [`Scorer::begin`].
    pub fn frames(&self) -> u32 {
        self.frames
    }

    /// log-likelihood of model `i` (table order) so far.
    pub fn log_likelihood(&self, i: usize) -> Option<f32> {
        self.models[..self.count]
            .get(i)
            .map(Forward::log_likelihood)
    }

    fn score(&self, table: &ModelTable<'_>, i: usize) -> Option<Score> {
        let m = table.model(i)?;
        Some(Score {
            model_id: m.id,
            kind: m.kind,
            concept_id: m.concept_id,
            log_likelihood: self.log_likelihood(i)?,
        })
    }

    /// The leading model so far and its concept's name (ties: lower model id).
    pub fn best<'t>(&self, table: &ModelTable<'t>) -> Option<(Score, &'t str)> {
        let mut best: Option<(Score, &'t str)> = None;
        for i in 0..self.count {
            let (Some(s), Some(m)) = (self.score(table, i), table.model(i)) else {
                continue;
            };
            if best.is_none_or(|(b, _)| before(&s, &b)) {
                best = Some((s, m.name));
            }
        }
        best
    }

    /// Every model, best first.
    pub fn ranking(&self, table: &ModelTable<'_>) -> Ranking {
        let mut scores = heapless::Vec::new();
        for i in 0..self.count {
            if let Some(s) = self.score(table, i) {
                // At most MAX_MODELS == MAX_RANKING scores: the push cannot fail.
                let _ = scores.push(s);
            }
        }
        // Insertion sort: at most 64 entries, no allocation, stable.
        for k in 1..scores.len() {
            let mut j = k;
            while j > 0 && before(&scores[j], &scores[j - 1]) {
                scores.swap(j, j - 1);
                j -= 1;
            }
        }
        let mut best_name = heapless::String::<MAX_NAME>::new();
        if let Some(name) = self.best(table).map(|(_, n)| n) {
            let _ = best_name.push_str(name);
        }
        Ranking {
            frames: self.frames,
            best_name,
            scores,
        }
    }
}

/// Ranking order: higher log-likelihood first, then lower model id.
fn before(a: &Score, b: &Score) -> bool {
    match b.log_likelihood.total_cmp(&a.log_likelihood) {
        core::cmp::Ordering::Less => true,
        core::cmp::Ordering::Greater => false,
        core::cmp::Ordering::Equal => a.model_id < b.model_id,
    }
}
