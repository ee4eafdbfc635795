//! The streaming scorer: the forward state of every model of the active table, updated frame by frame
//! (the per-model step is in [`crate::forward`]), ranked at the end of a demonstration.

use marionette_protocol::table::{ModelTable, MAX_MODELS};
use marionette_protocol::ModelKind;
use marionette_protocol::{Ranking, Score, MAX_NAME};

pub use crate::forward::{forward_step, score_sequence, Forward, MIN_SCALE};
use crate::forward::{log_step, step, Arrays, Scratch, MIN_DENSE_TRANSITION};

/// The forward states of every model of a table, for one demonstration at a time.
pub struct Scorer {
    models: [Forward; MAX_MODELS],
    places: [Place; MAX_MODELS],
    count: usize,
    frames: u32,
}

/// Where a model's arrays are in the table (found at [`Scorer::begin`], so frames skip the record parsing).
#[derive(Debug, Clone, Copy)]
struct Place {
    word: u32,
    n: u8,
    d: u8,
    log_domain: bool,
}

impl Place {
    const NONE: Self = Self {
        word: u32::MAX,
        n: 0,
        d: 0,
        log_domain: false,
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
        let places = self.places.iter_mut().zip(self.models.iter_mut());
        for (i, (p, f)) in places.enumerate().take(self.count) {
            *p = match (table.model(i), table.arrays_word(i)) {
                (Some(m), Some(word)) => Place {
                    word: word as u32,
                    n: m.n_states as u8,
                    d: m.dim as u8,
                    log_domain: m.trans.iter().any(|t| t < MIN_DENSE_TRANSITION),
                },
                _ => Place::NONE,
            };
            f.set_log_domain(p.log_domain);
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
                Some(a) if x.len() >= a.d && p.log_domain => log_step(&a, f, x, first),
                Some(a) if x.len() >= a.d => step(&a, f, x, first, &mut scratch),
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

    /// What the device recognises so far, by the paper's recall rule: the most likely LTM prototype names
    /// the concept, and WM exemplars only when no prototype is loaded (ties: lower model id).
    pub fn best<'t>(&self, table: &ModelTable<'t>) -> Option<(Score, &'t str)> {
        let mut best: Option<(Score, &'t str)> = None;
        let mut best_proto: Option<(Score, &'t str)> = None;
        for i in 0..self.count {
            let (Some(s), Some(m)) = (self.score(table, i), table.model(i)) else {
                continue;
            };
            if best.is_none_or(|(b, _)| before(&s, &b)) {
                best = Some((s, m.name()));
            }
            if s.kind == ModelKind::Prototype && best_proto.is_none_or(|(b, _)| before(&s, &b)) {
                best_proto = Some((s, m.name()));
            }
        }
        best_proto.or(best)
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
