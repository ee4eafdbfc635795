//! Figure 3: one demonstration through the LTM-then-WM search, and recall.

use std::collections::HashSet;

use super::capacity::fit_capacity;
use super::consolidate::try_clustering;
use super::ids::{ConceptId, ModelId};
use super::memory::{Concept, Memory, Model, ModelKind};
use super::rank::{rank_concepts, ConceptScore};
use super::reject;
use super::{Judgment, LearnerConfig, Rules, Teacher};
use crate::hmm::{HmmError, Sequence};

/// What the learner did with a demonstration.
#[derive(Clone, Debug, PartialEq)]
pub enum Action {
    /// A rewarded prototype absorbed the demo (Figure 3, line 9).
    UpdatedPrototype(ModelId),
    /// The demo became an exemplar of a rewarded concept (lines 11 and 22).
    NewExemplar(ModelId),
    /// Every concept was rejected: the demo founded a new concept (line 28).
    NewConcept(ConceptId, ModelId),
}

/// The record of one learning step.
#[derive(Clone, Debug, PartialEq)]
pub struct Outcome {
    /// The teacher's first reinforcement: +1 reward, −1 punishment, 0 when nothing was guessed (memory was
    /// empty, or the teacher said a demo the robot rejected is a new concept).
    pub first_reinforcement: i8,
    /// Punishments before the reward (or before a new concept was made).
    pub punishments: usize,
    /// The concept the demo now belongs to.
    pub concept: ConceptId,
    /// What was stored.
    pub action: Action,
    /// Prototypes that consolidation made in this step.
    pub consolidated: Vec<ModelId>,
}

/// A recognised demonstration.
#[derive(Clone, Debug, PartialEq)]
pub struct Recognition {
    /// The concept of the winning model.
    pub concept: ConceptId,
    /// The winning model.
    pub model: ModelId,
    /// Its log-likelihood.
    pub log_likelihood: f64,
    /// Its score minus the runner-up concept's (infinite when no other concept was ranked).
    pub margin: f64,
}

/// The learner: a memory and the rules that change it.
#[derive(Clone, Debug)]
pub struct Learner {
    /// What it knows.
    pub memory: Memory,
}

impl Learner {
    /// A learner with an empty memory.
    pub fn new(config: LearnerConfig, seed: u64) -> Self {
        Learner {
            memory: Memory::new(config, seed),
        }
    }

    /// A learner with an empty memory that perceives strokes with `features` (recorded in the memory).
    pub fn with_features(
        config: LearnerConfig,
        features: crate::data::FeatureConfig,
        seed: u64,
    ) -> Self {
        Learner {
            memory: Memory::with_features(config, features, seed),
        }
    }

    /// Its configuration.
    pub fn config(&self) -> &LearnerConfig {
        &self.memory.config
    }

    /// `log P(x | λ)` for every model, as the device would report them.
    pub fn score(&self, x: &Sequence) -> Vec<(ModelId, f64)> {
        self.memory
            .models
            .iter()
            .map(|m| (m.id, m.hmm.log_likelihood(x)))
            .collect()
    }

    /// Learns from one demonstration, scoring it here.
    pub fn observe(
        &mut self,
        x: &Sequence,
        teacher: &mut dyn Teacher,
    ) -> Result<Outcome, HmmError> {
        let scores = self.score(x);
        self.observe_scored(x, &scores, teacher)
    }

    /// Learns from one demonstration given its log-likelihood under each model (scored here or by the
    /// device; models without a score are not tried).
    pub fn observe_scored(
        &mut self,
        x: &Sequence,
        scores: &[(ModelId, f64)],
        teacher: &mut dyn Teacher,
    ) -> Result<Outcome, HmmError> {
        // A memory that rejects asks first whether a demo the robot rejects is a new concept: yes skips
        // the search and its punishments.
        let mut outcome =
            if reject::rejects(&self.memory, scores, x.len()) && teacher.is_new_concept() {
                self.memory.demos_seen += 1;
                self.new_concept(x, teacher, 0, 0)?
            } else {
                match self.memory.config.rules {
                    Rules::Paper => self.search_paper(x, scores, teacher)?,
                    Rules::AllModels => self.search_concepts(x, scores, teacher)?,
                }
            };
        if let Some(max) = self.memory.config.max_models {
            outcome
                .consolidated
                .extend(fit_capacity(&mut self.memory, max, outcome.concept)?);
        }
        Ok(outcome)
    }

    /// Figure 3 as the paper has it: LTM prototypes of untried concepts by likelihood, then WM exemplars.
    fn search_paper(
        &mut self,
        x: &Sequence,
        scores: &[(ModelId, f64)],
        teacher: &mut dyn Teacher,
    ) -> Result<Outcome, HmmError> {
        self.memory.demos_seen += 1;
        let mut tried: HashSet<ConceptId> = HashSet::new();
        let mut first = 0i8;
        let mut punishments = 0;
        for kind in [ModelKind::Prototype, ModelKind::Exemplar] {
            while let Some((model, ll)) = self.best_untried(scores, kind, &tried) {
                let concept = self
                    .memory
                    .model(model)
                    .expect("scored model exists")
                    .concept;
                tried.insert(concept);
                let judgment = teacher.judge(concept);
                if first == 0 {
                    first = if judgment == Judgment::Reward { 1 } else { -1 };
                }
                if judgment == Judgment::Punish {
                    punishments += 1;
                    continue;
                }
                let (action, consolidated) = self.absorb(x, model, kind, ll, concept)?;
                return Ok(Outcome {
                    first_reinforcement: first,
                    punishments,
                    concept,
                    action,
                    consolidated,
                });
            }
        }
        self.new_concept(x, teacher, first, punishments)
    }

    /// Figure 3 over concepts: every concept in the order of its best model (prototype or exemplar); the
    /// rewarded concept's best prototype absorbs `x` if `x` is likely enough under it (ll_min), else `x`
    /// becomes an exemplar of it.
    fn search_concepts(
        &mut self,
        x: &Sequence,
        scores: &[(ModelId, f64)],
        teacher: &mut dyn Teacher,
    ) -> Result<Outcome, HmmError> {
        self.memory.demos_seen += 1;
        let ranked = rank_concepts(
            &self.memory,
            scores,
            &[ModelKind::Prototype, ModelKind::Exemplar],
        );
        let mut first = 0i8;
        for (punishments, c) in ranked.iter().enumerate() {
            let judgment = teacher.judge(c.concept);
            if first == 0 {
                first = if judgment == Judgment::Reward { 1 } else { -1 };
            }
            if judgment == Judgment::Punish {
                continue;
            }
            let proto = rank_concepts(&self.memory, scores, &[ModelKind::Prototype])
                .into_iter()
                .find(|p| p.concept == c.concept);
            let (action, consolidated) = match proto {
                Some(p) => self.absorb(
                    x,
                    p.model,
                    ModelKind::Prototype,
                    p.log_likelihood,
                    c.concept,
                )?,
                None => {
                    self.absorb(x, c.model, ModelKind::Exemplar, c.log_likelihood, c.concept)?
                }
            };
            return Ok(Outcome {
                first_reinforcement: first,
                punishments,
                concept: c.concept,
                action,
                consolidated,
            });
        }
        self.new_concept(x, teacher, first, ranked.len())
    }

    /// Every concept was rejected (Figure 3, line 28): `x` founds a new one.
    fn new_concept(
        &mut self,
        x: &Sequence,
        teacher: &mut dyn Teacher,
        first: i8,
        punishments: usize,
    ) -> Result<Outcome, HmmError> {
        let concept = self.memory.next_concept;
        self.memory.next_concept += 1;
        let name = teacher.name_new_concept(concept);
        self.memory.concepts.push(Concept { id: concept, name });
        let model = self.new_exemplar(x, concept)?;
        Ok(Outcome {
            first_reinforcement: first,
            punishments,
            concept,
            action: Action::NewConcept(concept, model),
            consolidated: Vec::new(),
        })
    }

    /// The rewarded branch: update the prototype when `x` is likely enough, else a new exemplar.
    fn absorb(
        &mut self,
        x: &Sequence,
        model: ModelId,
        kind: ModelKind,
        ll: f64,
        concept: ConceptId,
    ) -> Result<(Action, Vec<ModelId>), HmmError> {
        let mode = self.memory.config.ll_min;
        let m = self.memory.model(model).expect("model exists");
        let value = match mode {
            super::LlMin::PerDemo => ll,
            super::LlMin::PerFrame => ll / x.len().max(1) as f64,
        };
        if kind == ModelKind::Prototype && value >= m.threshold(mode) {
            self.update_prototype(model, x)?;
            return Ok((Action::UpdatedPrototype(model), Vec::new()));
        }
        let id = self.new_exemplar(x, concept)?;
        let consolidated = try_clustering(&mut self.memory, concept)?;
        Ok((Action::NewExemplar(id), consolidated))
    }

    fn best_untried(
        &self,
        scores: &[(ModelId, f64)],
        kind: ModelKind,
        tried: &HashSet<ConceptId>,
    ) -> Option<(ModelId, f64)> {
        scores
            .iter()
            .filter_map(|&(id, ll)| {
                let m = self.memory.model(id)?;
                (m.kind == kind && !tried.contains(&m.concept)).then_some((id, ll))
            })
            .max_by(|a, b| a.1.total_cmp(&b.1).then(b.0.cmp(&a.0)))
    }

    fn new_exemplar(&mut self, x: &Sequence, concept: ConceptId) -> Result<ModelId, HmmError> {
        let mem = &mut self.memory;
        let (hmm, _) =
            mem.config
                .exemplar_hmm()
                .fit(std::slice::from_ref(x), &[1.0], &mut mem.rng)?;
        let id = mem.next_model;
        mem.next_model += 1;
        let mut m = Model {
            id,
            kind: ModelKind::Exemplar,
            concept,
            hmm,
            demos: vec![x.clone()],
            ll_min: (0.0, 0.0),
            revision: 0,
        };
        m.refresh_ll_min();
        mem.models.push(m);
        Ok(id)
    }

    /// Re-estimates a prototype with one more demo: Baum-Welch from its current parameters over all its
    /// demos and `x`, so the prototype counts as the `n` demos it holds.
    fn update_prototype(&mut self, id: ModelId, x: &Sequence) -> Result<(), HmmError> {
        let cfg = self.memory.config.hmm.clone();
        let m = self
            .memory
            .models
            .iter_mut()
            .find(|m| m.id == id)
            .expect("model exists");
        m.demos.push(x.clone());
        let weights = vec![1.0; m.demos.len()];
        let (hmm, _) = cfg.refine(m.hmm.clone(), &m.demos, &weights)?;
        m.hmm = hmm;
        m.revision += 1;
        m.refresh_ll_min();
        Ok(())
    }

    /// Recall (section 4.3) under the rules: the concept of the best model ([`Learner::concept_ranking`]).
    pub fn recall(&self, x: &Sequence) -> Option<Recognition> {
        self.recall_scored(&self.score(x))
    }

    /// Recall from given scores.
    pub fn recall_scored(&self, scores: &[(ModelId, f64)]) -> Option<Recognition> {
        let ranked = self.concept_ranking(scores);
        let best = ranked.first()?;
        Some(Recognition {
            concept: best.concept,
            model: best.model,
            log_likelihood: best.log_likelihood,
            margin: ranked
                .get(1)
                .map_or(f64::INFINITY, |r| best.log_likelihood - r.log_likelihood),
        })
    }

    /// The concepts recall chooses from, best first, each with its best model and score: under the paper's
    /// rules only LTM prototypes count once any exists (WM exemplars before); under [`Rules::AllModels`]
    /// every model does.
    pub fn concept_ranking(&self, scores: &[(ModelId, f64)]) -> Vec<ConceptScore> {
        rank_concepts(&self.memory, scores, self.memory.ranked_kinds())
    }
}
