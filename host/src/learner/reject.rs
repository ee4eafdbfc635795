//! Rejection: "none of the concepts I know". Each concept gets a threshold on the per-frame log-likelihood
//! (`log P(x|λ) / T`) of its best model, calibrated from the concept's own training demos; a demonstration
//! whose best concept scores below that concept's threshold is rejected.
//!
//! The calibration (measured on `classes.jsonl`, see host/README.md): every demo a concept keeps is scored
//! by the concept's models as recall would rank them, leaving out the exemplar built from that very demo
//! (an exemplar fits its own demo far better than any new one; a prototype of many demos does not, so it
//! scores its own); the threshold is the `quantile` of those scores minus `margin`. A concept with fewer
//! than two such scores (one exemplar and nothing else) takes its one model's own score minus
//! `single_margin`. Per-frame scores reject better here than raw log-likelihoods or `ll/√T`, and the
//! concept's held-out scores better than each model's own, a margin over the runner-up concept, or one
//! global threshold (GRT's normalised likelihoods).

use std::collections::BTreeMap;

use marionette_protocol::message::ModelKind as WireKind;
use marionette_protocol::recall::{
    self, Calibration, Candidate, RecallConfig, RecallRule, ScoreNorm,
};
use serde::Serialize;

use super::ids::{ConceptId, ModelId};
use super::memory::{Memory, ModelKind};
use super::Rules;

mod config;
pub use config::RejectConfig;

/// A score as rejection compares it: nats per frame.
pub fn per_frame(log_likelihood: f64, frames: usize) -> f64 {
    log_likelihood / frames.max(1) as f64
}

/// Every concept's threshold on the per-frame score of its best model.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Thresholds {
    /// By concept; a concept without an entry never rejects.
    pub per_concept: BTreeMap<ConceptId, f64>,
}

impl Thresholds {
    /// Calibrates every concept of `mem` from the demos it keeps ([`held_out`]).
    pub fn calibrate(mem: &Memory, cfg: &RejectConfig) -> Thresholds {
        let mut per_concept = BTreeMap::new();
        for (concept, demos) in held_out(mem) {
            let mut held_out = Vec::new();
            let mut own = Vec::new();
            for d in &demos {
                let best = d
                    .scores
                    .iter()
                    .map(|&(_, ll)| per_frame(ll, d.frames))
                    .max_by(f64::total_cmp);
                if let Some(s) = best {
                    held_out.push(s);
                } else if let Some(s) = d.own {
                    own.push(s);
                }
            }
            let threshold = if held_out.len() >= 2 {
                held_out.sort_by(f64::total_cmp);
                let q = cfg.quantile.clamp(0.0, 1.0);
                held_out[(q * (held_out.len() - 1) as f64).floor() as usize] - cfg.margin
            } else if let Some(s) = held_out.first().or(own.first()) {
                s - cfg.single_margin
            } else {
                continue;
            };
            per_concept.insert(concept, threshold);
        }
        Thresholds { per_concept }
    }

    /// A concept's threshold (`-inf`: never rejects).
    pub fn of(&self, concept: ConceptId) -> f64 {
        self.per_concept
            .get(&concept)
            .copied()
            .unwrap_or(f64::NEG_INFINITY)
    }
}

/// One demo a concept keeps, scored as calibration scores it.
#[derive(Clone, Debug, PartialEq)]
pub struct HeldOutDemo {
    /// The demo's frames.
    pub frames: usize,
    /// Log-likelihoods under every model of the concept that recall ranks, except the exemplar built from
    /// this very demo (a prototype scores its own demos).
    pub scores: Vec<(ModelId, f64)>,
    /// When `scores` is empty and the owner is ranked (a lone exemplar): its per-frame score of its own demo.
    pub own: Option<f64>,
}

/// Every demo each concept of `mem` keeps, scored by the concept's models as recall would rank them,
/// leaving out the exemplar made from that demo: an exemplar fits its own demo far better than any new one.
pub fn held_out(mem: &Memory) -> BTreeMap<ConceptId, Vec<HeldOutDemo>> {
    let kinds = mem.ranked_kinds();
    let mut out = BTreeMap::new();
    for c in &mem.concepts {
        let models: Vec<_> = mem
            .models
            .iter()
            .filter(|m| m.concept == c.id && kinds.contains(&m.kind))
            .collect();
        let mut demos = Vec::new();
        for owner in mem.models.iter().filter(|m| m.concept == c.id) {
            for x in &owner.demos {
                let scores: Vec<_> = models
                    .iter()
                    .filter(|m| m.id != owner.id || m.kind == ModelKind::Prototype)
                    .map(|m| (m.id, m.hmm.log_likelihood(x)))
                    .collect();
                let own = (scores.is_empty() && models.iter().any(|m| m.id == owner.id))
                    .then(|| per_frame(owner.hmm.log_likelihood(x), x.len()));
                demos.push(HeldOutDemo {
                    frames: x.len(),
                    scores,
                    own,
                });
            }
        }
        out.insert(c.id, demos);
    }
    out
}

/// Recall with rejection, from the models' log-likelihoods of one demo of `frames` frames.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Decision {
    /// The best concept and its best model, rejection aside (`None`: no model was ranked).
    pub best: Option<(ConceptId, ModelId)>,
    /// The concept recognised: the best one unless its score is below its threshold.
    pub recognized: Option<ConceptId>,
    /// The best concept's per-frame score minus its threshold (negative: rejected).
    pub slack: f64,
    /// The best concept's per-frame score minus the runner-up concept's (`+inf` with one concept).
    pub margin: f64,
}

/// The recall rule of `mem`'s learner as a model table carries it: the paper's (prototypes first) or
/// every model.
pub fn recall_rule(mem: &Memory) -> RecallRule {
    match mem.config.rules {
        Rules::Paper => RecallRule::Paper,
        Rules::AllModels => RecallRule::AllModels,
    }
}

/// What a model table written from `mem` decides with: the memory's rule, rejection as the memory records
/// it ([`Memory::reject`]).
pub fn recall_config(mem: &Memory) -> RecallConfig {
    RecallConfig {
        rule: recall_rule(mem),
        reject: mem.reject.is_some(),
    }
}

impl Thresholds {
    /// The thresholds a model table written from `mem` carries: calibrated with the memory's own
    /// [`RejectConfig`], none when it does not reject.
    pub fn of_memory(mem: &Memory) -> Thresholds {
        mem.reject
            .map(|cfg| Thresholds::calibrate(mem, &cfg))
            .unwrap_or_default()
    }

    /// The calibration of a model of `concept` in a model table: the per-frame log-likelihood, unscaled,
    /// against the concept's threshold (in f32, as the table holds it; `-inf`: never rejects).
    pub fn calibration(&self, concept: ConceptId) -> Calibration {
        Calibration {
            norm: ScoreNorm::PerFrame,
            offset: 0.0,
            scale: 1.0,
            reject_below: self.of(concept) as f32,
        }
    }
}

/// A host id as the wire's 16 bits. Tables refuse larger ids, so only a memory no device can hold meets
/// the fallback; it serves there to break ties only (models) or is never met (concepts: one per name).
fn wire_id(id: u32) -> u16 {
    u16::try_from(id).unwrap_or(u16::MAX)
}

/// Decides on one demo with `thresholds` by the device's own decision (`marionette_protocol::recall::decide`
/// over the f32 scores, the memory's rule, rejection on), so the host and a device holding the same
/// thresholds answer alike: the best concept as recall ranks them ([`Memory::ranked_kinds`], ties to the
/// lower model id), rejected when its per-frame score is below its threshold. Scores of models not in
/// `mem` are ignored.
pub fn decide(
    mem: &Memory,
    thresholds: &Thresholds,
    scores: &[(ModelId, f64)],
    frames: usize,
) -> Decision {
    let models: Vec<(ModelId, ConceptId)> = scores
        .iter()
        .filter_map(|&(id, _)| mem.model(id).map(|m| (id, m.concept)))
        .collect();
    let candidates = scores.iter().filter_map(|&(id, ll)| {
        let m = mem.model(id)?;
        Some(Candidate {
            model_id: wire_id(id),
            kind: match m.kind {
                ModelKind::Prototype => WireKind::Prototype,
                ModelKind::Exemplar => WireKind::Exemplar,
            },
            concept_id: wire_id(m.concept),
            calibration: thresholds.calibration(m.concept),
            log_likelihood: ll as f32,
        })
    });
    let config = RecallConfig {
        rule: recall_rule(mem),
        reject: true,
    };
    let frames = u32::try_from(frames).unwrap_or(u32::MAX);
    let d = recall::decide(config, frames, candidates);
    let Some((model, concept)) = d.best.map(|at| models[at]) else {
        return Decision {
            best: None,
            recognized: None,
            slack: f64::NEG_INFINITY,
            margin: 0.0,
        };
    };
    let slack = f64::from(d.score) - f64::from(thresholds.calibration(concept).reject_below);
    Decision {
        best: Some((concept, model)),
        recognized: d.recognized.map(|_| concept),
        slack,
        margin: f64::from(d.margin),
    }
}

/// Whether the robot rejects a demo of `frames` frames scored `scores` (a device holding `mem`'s tables
/// answers "none of the concepts"): `mem` rejects ([`Memory::reject`]), some model was scored, and the best
/// concept is below its threshold. Then the teach search asks the teacher first whether the demo is a new
/// concept ([`super::Teacher::is_new_concept`]).
pub fn rejects(mem: &Memory, scores: &[(ModelId, f64)], frames: usize) -> bool {
    if mem.reject.is_none() {
        return false;
    }
    let d = decide(mem, &Thresholds::of_memory(mem), scores, frames);
    d.best.is_some() && d.recognized.is_none()
}

#[cfg(test)]
mod tests {
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::hmm::Sequence;
    use crate::learner::{Learner, LearnerConfig, OracleTeacher};

    fn stroke(rng: &mut ChaCha8Rng, dx: f64, dy: f64, len: usize) -> Sequence {
        let frames: Vec<[f64; 2]> = (0..len)
            .map(|_| [dx + rng.gen_range(-0.6..0.6), dy + rng.gen_range(-0.6..0.6)])
            .collect();
        Sequence::from_frames(&frames).unwrap()
    }

    fn taught(rng: &mut ChaCha8Rng) -> Learner {
        let cfg = LearnerConfig {
            hmm: crate::hmm::HmmConfig {
                n_states: 3,
                ..Default::default()
            },
            ..Default::default()
        };
        let mut l = Learner::new(cfg, 3);
        let mut t = OracleTeacher::new();
        for i in 0..8 {
            let (name, dx, dy) = if i % 2 == 0 {
                ("right", 3.0, 0.0)
            } else {
                ("down", 0.0, 3.0)
            };
            t.present(name);
            l.observe(&stroke(rng, dx, dy, 30), &mut t).unwrap();
        }
        l
    }

    #[test]
    fn a_stroke_never_taught_is_rejected_and_taught_ones_are_recognised() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let l = taught(&mut rng);
        let th = Thresholds::calibrate(&l.memory, &RejectConfig::default());
        assert_eq!(th.per_concept.len(), 2, "{th:?}");
        let decide_on = |x: &Sequence| decide(&l.memory, &th, &l.score(x), x.len());
        // The threshold sits at a low quantile of the concept's held-out scores: most new demos of a taught
        // concept pass it, a stroke in the opposite direction never does.
        let (mut kept, mut rejected) = (0, 0);
        for _ in 0..40 {
            let right = decide_on(&stroke(&mut rng, 3.0, 0.0, 30));
            assert_eq!(right.best.map(|b| b.0), Some(1), "{right:?}");
            assert!(right.margin > 0.0);
            kept += usize::from(right.recognized == Some(1));
            let left = decide_on(&stroke(&mut rng, -3.0, 0.0, 30));
            assert!(left.best.is_some() && left.recognized.is_none() == (left.slack < 0.0));
            rejected += usize::from(left.recognized.is_none());
        }
        assert!(
            kept >= 34 && rejected == 40,
            "kept {kept}, rejected {rejected}"
        );
        // Without thresholds nothing is rejected: the nearest concept is named.
        let x = stroke(&mut rng, -3.0, 0.0, 30);
        let none = decide(&l.memory, &Thresholds::default(), &l.score(&x), x.len());
        assert!(none.recognized.is_some() && none.slack == f64::INFINITY);
    }

    #[test]
    fn a_memory_that_rejects_writes_its_thresholds_into_the_model_table() {
        use marionette_protocol::message::Capacities;
        use marionette_protocol::table::ModelTable;
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut l = taught(&mut rng);
        let caps = Capacities::DEFAULT_DEVICE;
        // Without rejection: no flag, every threshold -inf.
        let plain = crate::tables::model_table_for(&l.memory, &caps).unwrap();
        let t = ModelTable::parse(&plain.bytes).unwrap();
        assert!(!t.recall().reject);
        assert!((0..t.len()).all(|i| t.model(i).unwrap().calibration == Calibration::DEFAULT));
        l.memory.reject = Some(RejectConfig::default());
        let th = Thresholds::of_memory(&l.memory);
        assert_eq!(
            th,
            Thresholds::calibrate(&l.memory, &RejectConfig::default())
        );
        let built = crate::tables::model_table_for(&l.memory, &caps).unwrap();
        let t = ModelTable::parse(&built.bytes).unwrap();
        assert!(t.recall().reject);
        assert_eq!(t.recall().rule, recall_rule(&l.memory));
        assert_eq!(t.len(), l.memory.models.len());
        for i in 0..t.len() {
            let m = t.model(i).unwrap();
            let c = m.calibration;
            assert_eq!((c.norm, c.offset, c.scale), (ScoreNorm::PerFrame, 0.0, 1.0));
            assert_eq!(c.reject_below, th.of(u32::from(m.concept_id)) as f32);
            assert!(c.reject_below.is_finite());
        }
        // The table's decision is `decide`'s on the same scores.
        for dx in [3.0, -3.0] {
            let x = stroke(&mut rng, dx, 0.0, 30);
            let scores = l.score(&x);
            let host = decide(&l.memory, &th, &scores, x.len());
            let candidates = (0..t.len()).map(|i| {
                let m = t.model(i).unwrap();
                let ll = scores.iter().find(|s| s.0 == u32::from(m.id)).unwrap().1;
                Candidate {
                    model_id: m.id,
                    kind: m.kind,
                    concept_id: m.concept_id,
                    calibration: m.calibration,
                    log_likelihood: ll as f32,
                }
            });
            let device = recall::decide(t.recall(), 30, candidates);
            assert_eq!(device.recognized.map(u32::from), host.recognized);
            assert_eq!(f64::from(device.margin), host.margin);
        }
    }

    #[test]
    fn thresholds_follow_the_quantile_and_margins() {
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let l = taught(&mut rng);
        let base = Thresholds::calibrate(&l.memory, &RejectConfig::default());
        let wider = Thresholds::calibrate(
            &l.memory,
            &RejectConfig {
                margin: 1.25,
                ..Default::default()
            },
        );
        for (c, t) in &base.per_concept {
            assert!((t - 1.0 - wider.of(*c)).abs() < 1e-9);
        }
        // A lone exemplar takes its own score minus `single_margin`.
        let mut one = Learner::new(l.memory.config.clone(), 1);
        let mut t = OracleTeacher::new();
        t.present("right");
        let x = stroke(&mut rng, 3.0, 0.0, 30);
        one.observe(&x, &mut t).unwrap();
        let th = Thresholds::calibrate(&one.memory, &RejectConfig::default());
        let own = per_frame(one.memory.models[0].hmm.log_likelihood(&x), x.len());
        assert!((th.of(1) - (own - 1.6)).abs() < 1e-9);
        assert_eq!(Thresholds::default().of(1), f64::NEG_INFINITY);
        // An empty memory decides nothing.
        let empty = Learner::new(l.memory.config.clone(), 1);
        let d = decide(&empty.memory, &th, &[], 30);
        assert_eq!((d.best, d.recognized), (None, None));
    }
}
