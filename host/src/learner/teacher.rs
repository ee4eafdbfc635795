//! Teachers: whoever says yes or no to what the robot performed.

use std::collections::HashMap;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::ConceptId;

/// The teacher's answer to a performance.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Judgment {
    /// Same meaning as the demonstration.
    Reward,
    /// Different meaning.
    Punish,
}

/// Judges the robot's guesses. The learner tells it of concepts it makes, so that it can name them; the
/// name is stored as an opaque string and never read by the learner.
pub trait Teacher {
    /// The robot performed `concept` in answer to the current demonstration.
    fn judge(&mut self, concept: ConceptId) -> Judgment;
    /// The learner made a new concept from the current demonstration; returns a name for it.
    fn name_new_concept(&mut self, concept: ConceptId) -> String;
    /// The robot knows none of its concepts in the current demonstration (a memory that rejects: no
    /// concept's threshold is met): is it a new concept? Yes makes one straight away, with no guess to
    /// punish; no lets the search guess as it would without rejection. A teacher that cannot tell says no.
    fn is_new_concept(&mut self) -> bool {
        false
    }
    /// The session shows the teacher the demonstration it is about to teach (the learner never calls this:
    /// it sees only features). A person made the demo and needs no telling; the oracle reads its `concept`.
    fn shown(&mut self, _demo: &crate::data::Demo) {}
    /// `concept` was named `name` without asking (a resumed session replays the name this teacher gave
    /// before the interruption): a teacher that keeps what names mean takes it as its own.
    fn named(&mut self, _concept: ConceptId, _name: &str) {}
}

/// A teacher that knows each demo's meaning: it rewards when the guessed concept's meaning (the meaning
/// of the demo the concept was founded on) equals the current demo's.
#[derive(Clone, Debug, Default)]
pub struct OracleTeacher {
    meanings: HashMap<ConceptId, String>,
    current: Option<String>,
}

impl OracleTeacher {
    /// A teacher that has seen nothing yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// The teacher shows a demonstration whose meaning is `concept`.
    pub fn present(&mut self, concept: &str) {
        self.current = Some(concept.to_string());
    }

    /// What the teacher takes `concept` to mean.
    pub fn meaning(&self, concept: ConceptId) -> Option<&str> {
        self.meanings.get(&concept).map(String::as_str)
    }

    /// Re-learns the meanings of concepts, e.g. of a memory loaded from disk.
    pub fn remember(&mut self, concept: ConceptId, meaning: &str) {
        self.meanings.insert(concept, meaning.to_string());
    }
}

impl Teacher for OracleTeacher {
    fn judge(&mut self, concept: ConceptId) -> Judgment {
        match (&self.current, self.meanings.get(&concept)) {
            (Some(now), Some(m)) if now == m => Judgment::Reward,
            _ => Judgment::Punish,
        }
    }

    fn shown(&mut self, demo: &crate::data::Demo) {
        self.present(&demo.concept);
    }

    /// New when no concept it knows means what the current demo means.
    fn is_new_concept(&mut self) -> bool {
        let now = self.current.as_deref();
        !self.meanings.values().any(|m| Some(m.as_str()) == now)
    }

    fn name_new_concept(&mut self, concept: ConceptId) -> String {
        let meaning = self.current.clone().unwrap_or_default();
        self.meanings.insert(concept, meaning.clone());
        meaning
    }

    fn named(&mut self, concept: ConceptId, name: &str) {
        self.remember(concept, name);
    }
}

/// Wraps a teacher who errs: each judgment is flipped with probability `p` (seeded).
pub struct NoisyTeacher<T> {
    /// The teacher who means well.
    pub inner: T,
    p: f64,
    rng: ChaCha8Rng,
}

impl<T> NoisyTeacher<T> {
    /// Flips `inner`'s judgments with probability `p`.
    pub fn new(inner: T, p: f64, seed: u64) -> Self {
        NoisyTeacher {
            inner,
            p,
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }
}

impl<T: Teacher> Teacher for NoisyTeacher<T> {
    fn judge(&mut self, concept: ConceptId) -> Judgment {
        let j = self.inner.judge(concept);
        if self.rng.gen::<f64>() < self.p {
            match j {
                Judgment::Reward => Judgment::Punish,
                Judgment::Punish => Judgment::Reward,
            }
        } else {
            j
        }
    }

    fn name_new_concept(&mut self, concept: ConceptId) -> String {
        self.inner.name_new_concept(concept)
    }

    /// The question is answered as `inner` answers it: the noise is in the judgments of guesses.
    fn is_new_concept(&mut self) -> bool {
        self.inner.is_new_concept()
    }

    fn shown(&mut self, demo: &crate::data::Demo) {
        self.inner.shown(demo);
    }

    fn named(&mut self, concept: ConceptId, name: &str) {
        self.inner.named(concept, name);
    }
}
