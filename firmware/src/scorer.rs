//! The streaming scorer: the forward state of every model of the active table, updated frame by frame,
//! ranked at the end of a demonstration. Which step a model runs (dense scaled, chain, banded scaled, or
//! log domain; [`crate::forward`], [`crate::chain`], [`crate::banded`]) is decided once per model at
//! [`Scorer::begin`].

use marionette_protocol::recall::{decide, Candidate, Decision};
use marionette_protocol::table::{ModelTable, ModelView, DENSE_BAND, MAX_MODELS};
use marionette_protocol::{Ranking, Score, MAX_NAME};

use crate::arrays::{Arrays, Scratch, SCRATCH};
use crate::banded::{band_of, banded_step, DENSE};
use crate::chain::{chain_step, has_zero, safe_radius};
use crate::forward::{log_step, step, MIN_DENSE_TRANSITION};
pub use crate::forward::{Forward, MIN_SCALE};

/// How a model's frames are computed, from its transitions.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Path {
    /// Anything else: wholly in the log domain. (First: a `Place::NONE` is all zero bits, so that a new
    /// `Scorer` is a zeroed block, built in place.)
    Log,
    /// Every transition at least `MIN_DENSE_TRANSITION`: the dense scaled step.
    Dense,
    /// No backward transition, no jump beyond the band: the banded scaled step.
    Banded(u8),
    /// Banded, band 1 or 2: the chain step.
    Chain(u8),
    /// A chain with an exact zero among its band's transitions: the chain step, checking its terms.
    ChainZeros(u8),
}

impl Path {
    /// The path of a model of `n` states; `at(k)` is `(ln a_k, a_k)` of transition `k` (row-major).
    fn of(n: usize, at: impl Fn(usize) -> (f32, f32)) -> Self {
        let band = band_of(n, |k| at(k).0);
        if band != DENSE {
            Self::banded(n, band, at)
        } else if (0..n * n).all(|k| at(k).1 >= MIN_DENSE_TRANSITION) {
            Path::Dense
        } else {
            Path::Log
        }
    }

    /// A banded model's step: the chain step when its transitions allow it.
    fn banded(n: usize, band: u8, at: impl Fn(usize) -> (f32, f32)) -> Self {
        match band {
            1 | 2 if has_zero(n, band, |k| at(k).0) => Path::ChainZeros(band),
            1 | 2 => Path::Chain(band),
            _ => Path::Banded(band),
        }
    }

    fn of_arrays(a: &Arrays<'_>) -> Self {
        Self::of(a.n, |k| (a.log_trans[k], a.trans[k]))
    }

    /// The table carries the band of its transitions (validated when the table was opened), so a banded
    /// model needs no scan of its transitions here.
    fn of_view(m: &ModelView<'_>) -> Self {
        let at = |k| (m.log_trans.get(k), m.trans.get(k));
        if m.band != DENSE_BAND && (m.band as usize) < m.n_states {
            Self::banded(m.n_states, m.band, at)
        } else {
            Self::of(m.n_states, at)
        }
    }
}

/// One frame of model `a` by `path`; `radius` is a chain's [`safe_radius`].
#[inline(always)]
fn step_by(
    a: &Arrays<'_>,
    path: Path,
    radius: f32,
    f: &mut Forward,
    x: &[f32],
    first: bool,
    scratch: &mut Scratch,
) {
    match path {
        Path::Dense => step(a, f, x, first, scratch),
        Path::Banded(band) => banded_step(a, band as usize, f, x, first, scratch),
        Path::Chain(1) => chain_step::<1, false>(a, f, x, first, radius, scratch),
        Path::Chain(_) => chain_step::<2, false>(a, f, x, first, radius, scratch),
        Path::ChainZeros(1) => chain_step::<1, true>(a, f, x, first, radius, scratch),
        Path::ChainZeros(_) => chain_step::<2, true>(a, f, x, first, radius, scratch),
        Path::Log => log_step(a, f, x, first),
    }
}

/// One frame of model `a`, its path found from its arrays (no `Place`).
fn step_found(a: &Arrays<'_>, f: &mut Forward, x: &[f32], first: bool) {
    let path = Path::of_arrays(a);
    let radius = match path {
        Path::Chain(_) | Path::ChainZeros(_) => safe_radius(a),
        _ => 0.0,
    };
    step_by(a, path, radius, f, x, first, &mut Scratch::new())
}

/// One frame of the forward recursion for one model; `first` for the demo's first frame.
pub fn forward_step(m: &ModelView<'_>, f: &mut Forward, x: &[f32], first: bool) {
    match Arrays::of(m) {
        Some(a) if x.len() >= a.d => step_found(&a, f, x, first),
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
    let a = Arrays {
        n: m.n_states.min(marionette_protocol::table::MAX_STATES),
        d: m.dim.min(marionette_protocol::MAX_DIM),
        log_init: s(0),
        log_trans: s(1),
        trans: s(2),
        means: s(3),
        chol: s(4),
        log_norm: s(5),
    };
    if a.complete() && x.len() >= a.d {
        step_found(&a, f, x, first);
    }
}

/// log P(frames | model) of a whole sequence (`frames` row-major, `model.dim` values per frame).
pub fn score_sequence(m: &ModelView<'_>, frames: &[f32]) -> f32 {
    let mut f = Forward::new();
    for (t, x) in frames.chunks_exact(m.dim.max(1)).enumerate() {
        forward_step(m, &mut f, x, t == 0);
    }
    f.log_likelihood()
}

/// The forward states of every model of a table, for one demonstration at a time.
pub struct Scorer {
    models: [Forward; MAX_MODELS],
    places: [Place; MAX_MODELS],
    count: usize,
    frames: u32,
}

/// Where a model's arrays are in the table and how its frames run (found at [`Scorer::begin`], so frames
/// skip the record parsing).
#[derive(Debug, Clone, Copy)]
struct Place {
    word: u32,
    n: u8,
    d: u8,
    path: Path,
    /// A chain's [`safe_radius`].
    radius: f32,
}

impl Place {
    /// No model (`n` 0: `Arrays::at` finds none).
    const NONE: Self = Self {
        word: 0,
        n: 0,
        d: 0,
        path: Path::Log,
        radius: 0.0,
    };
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
            places: [Place::NONE; MAX_MODELS],
            count: 0,
            frames: 0,
        }
    }

    /// Starts a demonstration against the models of `table`.
    pub fn begin(&mut self, table: &ModelTable<'_>) {
        self.count = table.len().min(MAX_MODELS);
        self.frames = 0;
        self.models = [Forward::new(); MAX_MODELS];
        for (i, p) in self.places.iter_mut().enumerate().take(self.count) {
            *p = match (table.model(i), table.arrays_word(i)) {
                (Some(m), Some(word)) => {
                    let path = Path::of_view(&m);
                    let radius = match (path, Arrays::of(&m)) {
                        (Path::Chain(_) | Path::ChainZeros(_), Some(a)) => safe_radius(&a),
                        _ => 0.0,
                    };
                    Place {
                        word: word as u32,
                        n: m.n_states as u8,
                        d: m.dim as u8,
                        path,
                        radius,
                    }
                }
                _ => Place::NONE,
            };
        }
    }

    /// Scores one frame (`x` has the models' dimension) against every model.
    pub fn push(&mut self, table: &ModelTable<'_>, x: &[f32]) {
        let first = self.frames == 0;
        let words = table.as_f32();
        let mut scratch = Scratch::new();
        let models = self
            .models
            .iter_mut()
            .zip(&self.places)
            .enumerate()
            .take(self.count);
        for (i, (f, p)) in models {
            let fast =
                words.and_then(|w| Arrays::at(w, p.word as usize, p.n as usize, p.d as usize));
            match fast {
                Some(a) if x.len() >= a.d => {
                    step_by(&a, p.path, p.radius, f, x, first, &mut scratch)
                }
                Some(_) => {}
                None => {
                    if let Some(m) = table.model(i) {
                        forward_step(&m, f, x, first);
                    }
                }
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

    /// What the device recognises so far, by the table's recall rule ([`decide`], the function the host's
    /// recall calls too): the model the rule picks, the decision, and the recognised concept's name (empty
    /// when rejected). `None` when no model is loaded.
    pub fn best<'t>(&self, table: &ModelTable<'t>) -> Option<(Score, Decision, &'t str)> {
        // Table index of each candidate, so that `decide`'s choice maps back to its model.
        let mut index = heapless::Vec::<usize, MAX_MODELS>::new();
        let mut candidates = heapless::Vec::<Candidate, MAX_MODELS>::new();
        for i in 0..self.count {
            let (Some(m), Some(ll)) = (table.model(i), self.log_likelihood(i)) else {
                continue;
            };
            // At most MAX_MODELS models: the pushes cannot fail.
            let _ = index.push(i);
            let _ = candidates.push(Candidate {
                model_id: m.id,
                kind: m.kind,
                concept_id: m.concept_id,
                calibration: m.calibration,
                log_likelihood: ll,
            });
        }
        let decision = decide(table.recall(), self.frames, candidates.iter().copied());
        let i = *index.get(decision.best?)?;
        let name = match decision.recognized {
            Some(_) => table.model(i).map_or("", |m| m.name()),
            None => "",
        };
        Some((self.score(table, i)?, decision, name))
    }

    /// Every model, best log-likelihood first, and the decision of the table's rule.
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
        let (recognized, margin) = match self.best(table) {
            Some((_, decision, name)) => {
                let _ = best_name.push_str(name);
                (decision.recognized, decision.margin)
            }
            None => (None, 0.0),
        };
        Ranking {
            frames: self.frames,
            best_name,
            scores,
            recognized,
            margin,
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
