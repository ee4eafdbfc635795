//! Which concept a demonstration looks like: concepts ranked by the score of their best model, the ranking
//! that recall and every guess of Figure 3's search read under the rules.

use std::collections::HashMap;

use super::ids::{ConceptId, ModelId};
use super::memory::{Memory, ModelKind};
use super::Rules;

impl Memory {
    /// The kinds of model recall ranks under the memory's rules: under the paper's, only LTM prototypes
    /// once any exists (WM exemplars before); under [`Rules::AllModels`], every model.
    pub fn ranked_kinds(&self) -> &'static [ModelKind] {
        match self.config.rules {
            Rules::Paper if self.ltm_size() > 0 => &[ModelKind::Prototype],
            Rules::Paper => &[ModelKind::Exemplar],
            Rules::AllModels => &[ModelKind::Prototype, ModelKind::Exemplar],
        }
    }
}

/// One concept's standing for a demo: its best model among the kinds ranked, and that model's score.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ConceptScore {
    /// The concept.
    pub concept: ConceptId,
    /// Its best model.
    pub model: ModelId,
    /// Exemplar or prototype.
    pub kind: ModelKind,
    /// The model's `log P(x | λ)`.
    pub log_likelihood: f64,
}

/// Concepts ranked best first by their best model among `kinds` (scores of models not in memory, or of
/// other kinds, are ignored); equal scores go to the lower model id, so the ranking is deterministic.
pub fn rank_concepts(
    mem: &Memory,
    scores: &[(ModelId, f64)],
    kinds: &[ModelKind],
) -> Vec<ConceptScore> {
    let better = |a: &ConceptScore, b: &ConceptScore| {
        a.log_likelihood
            .total_cmp(&b.log_likelihood)
            .then(b.model.cmp(&a.model))
    };
    let mut best: HashMap<ConceptId, ConceptScore> = HashMap::new();
    for &(id, ll) in scores {
        let Some(m) = mem.model(id) else { continue };
        if !kinds.contains(&m.kind) {
            continue;
        }
        let s = ConceptScore {
            concept: m.concept,
            model: id,
            kind: m.kind,
            log_likelihood: ll,
        };
        best.entry(m.concept)
            .and_modify(|b| {
                if better(&s, b).is_gt() {
                    *b = s;
                }
            })
            .or_insert(s);
    }
    let mut ranked: Vec<ConceptScore> = best.into_values().collect();
    ranked.sort_by(|a, b| better(b, a));
    ranked
}
