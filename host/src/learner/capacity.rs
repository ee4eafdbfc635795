//! Keeping memory within what the device holds: while it has more models than `max`, the two closest
//! models of the concept holding the most are merged into one prototype of all their demos, so every
//! model the learner recalls with also fits in the device's table.

use super::ids::{ConceptId, ModelId};
use super::memory::{Memory, Model, ModelKind};
use crate::hmm::{HmmError, Sequence};

/// How far apart two models of one concept are, by their own demos: the mean per-frame log-likelihood each
/// model's demos lose under the other model, averaged both ways. Stored demos instead of Kulic's generated
/// sequences: deterministic and as cheap as scoring them.
fn demo_distance(a: &Model, b: &Model) -> f64 {
    let loss = |from: &Model, to: &Model| {
        let demos: Vec<&Sequence> = from.demos.iter().collect();
        let own = from.hmm.log_likelihoods(&demos);
        let other = to.hmm.log_likelihoods(&demos);
        let sum: f64 = demos
            .iter()
            .zip(own.iter().zip(&other))
            .map(|(d, (o, t))| (o - t) / d.len().max(1) as f64)
            .sum();
        sum / demos.len().max(1) as f64
    };
    (loss(a, b) + loss(b, a)) / 2.0
}

/// Merges models until memory holds at most `max`; ties between concepts go to `current` (the one just
/// taught), then to the lower id. A concept's last model is never merged away, so memory stays above
/// `max` only when it holds more than `max` concepts. Returns the prototypes made.
pub fn fit_capacity(
    mem: &mut Memory,
    max: usize,
    current: ConceptId,
) -> Result<Vec<ModelId>, HmmError> {
    let mut made = Vec::new();
    while mem.models.len() > max {
        let count = |c: ConceptId| mem.models.iter().filter(|m| m.concept == c).count();
        let Some(concept) = mem
            .concepts
            .iter()
            .map(|c| c.id)
            .filter(|&c| count(c) >= 2)
            .max_by_key(|&c| (count(c), c == current, std::cmp::Reverse(c)))
        else {
            break;
        };
        let members: Vec<&Model> = mem.models.iter().filter(|m| m.concept == concept).collect();
        let mut closest: Option<(f64, ModelId, ModelId)> = None;
        for (i, a) in members.iter().enumerate() {
            for b in &members[i + 1..] {
                let d = demo_distance(a, b);
                if closest.is_none_or(|(best, _, _)| d < best) {
                    closest = Some((d, a.id, b.id));
                }
            }
        }
        let (_, a, b) = closest.expect("a concept with two models has a pair");
        let demos: Vec<Sequence> = mem
            .models
            .iter()
            .filter(|m| m.id == a || m.id == b)
            .flat_map(|m| m.demos.iter().cloned())
            .collect();
        let weights = vec![1.0; demos.len()];
        let (hmm, _) = mem.config.hmm.fit(&demos, &weights, &mut mem.rng)?;
        mem.models.retain(|m| m.id != a && m.id != b);
        let id = mem.next_model;
        mem.next_model += 1;
        let mut proto = Model {
            id,
            kind: ModelKind::Prototype,
            concept,
            hmm,
            demos,
            ll_min: (0.0, 0.0),
            revision: 0,
        };
        proto.refresh_ll_min();
        mem.models.push(proto);
        made.push(id);
    }
    made.retain(|&id| mem.model(id).is_some());
    Ok(made)
}
