//! The incremental concept learner of the paper (section 4.1, Figure 3) and its recall (4.3).
//!
//! Concepts are sets of HMMs: exemplars (one demo each) in working memory, prototypes (consolidated from
//! several similar demos, keeping them) in long-term memory. For each demonstration the learner tries LTM
//! prototypes in order of likelihood, one concept at a time, then WM exemplars of untried concepts, and
//! makes a new concept when the teacher rejects them all. It sees only feature sequences: labels and
//! meanings stay with the [`Teacher`].

mod capacity;
mod consolidate;
mod ids;
mod learn;
mod memory;
mod rank;
pub mod reject;
mod teacher;
#[cfg(test)]
mod tests;

use serde::{Deserialize, Serialize};

use crate::data::FeatureConfig;
use crate::hmm::HmmConfig;

pub use ids::{ConceptId, ModelId};
pub use learn::{Action, Learner, Outcome, Recognition};
pub use memory::{Concept, Memory, MemoryError, Model, ModelKind};
pub use rank::ConceptScore;
pub use teacher::{Judgment, NoisyTeacher, OracleTeacher, Teacher};

/// How "high enough" is judged before a rewarded prototype absorbs a demo (Figure 3, line 8).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum LlMin {
    /// Compare `log P(x|λ)` with the lowest log-likelihood of the prototype's own demos.
    PerDemo,
    /// Compare both divided by their number of frames (length-independent).
    PerFrame,
}

/// Which rules the learner follows.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Rules {
    /// The paper's, exactly: recall and guesses from LTM prototypes first (WM only when LTM is empty, or
    /// after every LTM concept was tried), raw log-likelihoods.
    Paper,
    /// Concepts ranked by their best model of all, prototypes and exemplars alike, for recall and for
    /// every guess of Figure 3's search (measured in host/README.md).
    AllModels,
}

impl Rules {
    /// The name the CLI and reports use.
    pub fn name(self) -> &'static str {
        match self {
            Rules::Paper => "paper",
            Rules::AllModels => "all-models",
        }
    }
}

/// Memory files written before rules were recorded were taught with the paper's.
fn paper_rules() -> Rules {
    Rules::Paper
}

/// How an exemplar's HMM differs from a prototype's (`None`: as the prototype's).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ExemplarHmm {
    /// Hidden states.
    pub n_states: Option<usize>,
    /// Covariance floor, as a fraction of the demo's mean per-dimension variance.
    pub cov_floor: Option<f64>,
    /// Strength of the covariance prior, in frames.
    pub cov_prior_frames: Option<f64>,
}

/// Every parameter of the learner, with the paper's defaults where it gives them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LearnerConfig {
    /// The rules (memory files written before rules were recorded were taught with the paper's).
    #[serde(default = "paper_rules")]
    pub rules: Rules,
    /// The HMM of every prototype, and of exemplars unless `exemplar_hmm` is set (the paper: 10 states).
    pub hmm: HmmConfig,
    /// How the HMM of an exemplar (one demo) differs from a prototype's.
    #[serde(default)]
    pub exemplar: ExemplarHmm,
    /// The most models memory may hold (the device's table holds 64): beyond it, the two closest models of
    /// the concept holding the most are merged into one prototype. `None`: unbounded (the paper).
    #[serde(default)]
    pub max_models: Option<usize>,
    /// `K_cutoff` in `D_cutoff = μ − K_cutoff·σ` (the paper: 0.5).
    pub k_cutoff: f64,
    /// Clustering starts when a concept holds at least this many exemplars (the paper: 3).
    pub num_th: usize,
    /// A cluster of exemplars only (no prototype) needs at least this many to become a prototype (3).
    pub min_exemplars_per_cluster: usize,
    /// The ll_min test.
    pub ll_min: LlMin,
    /// Generated sequences averaged per Kulic distance.
    pub distance_samples: usize,
}

impl LearnerConfig {
    /// The paper's rules and parameters (its Tables 1-3): `--rules paper`.
    pub fn paper() -> Self {
        LearnerConfig {
            rules: Rules::Paper,
            hmm: HmmConfig::default(),
            exemplar: ExemplarHmm::default(),
            max_models: None,
            k_cutoff: 0.5,
            num_th: 3,
            min_exemplars_per_cluster: 3,
            ll_min: LlMin::PerDemo,
            distance_samples: 5,
        }
    }

    /// The perception a new memory taught with these rules gets unless told otherwise: the paper's for
    /// the paper's rules (its reproduction), the measured default ([`FeatureConfig::default`]) else.
    pub fn default_features(&self) -> FeatureConfig {
        match self.rules {
            Rules::Paper => FeatureConfig::paper(),
            Rules::AllModels => FeatureConfig::default(),
        }
    }

    /// The HMM an exemplar is fitted with: the prototypes' with the exemplar's differences.
    pub fn exemplar_hmm(&self) -> HmmConfig {
        let e = &self.exemplar;
        HmmConfig {
            n_states: e.n_states.unwrap_or(self.hmm.n_states),
            cov_floor: e.cov_floor.unwrap_or(self.hmm.cov_floor),
            cov_prior_frames: e.cov_prior_frames.unwrap_or(self.hmm.cov_prior_frames),
            ..self.hmm.clone()
        }
    }
}

impl Default for LearnerConfig {
    /// The measured defaults (host/README.md): [`Rules::AllModels`]; exemplars with a covariance floor of
    /// the data's variance and a prior of 3 frames (a single short demo cannot place a tight Gaussian);
    /// memory bounded by the device's 64 models.
    fn default() -> Self {
        LearnerConfig {
            rules: Rules::AllModels,
            exemplar: ExemplarHmm {
                n_states: None,
                cov_floor: Some(1.0),
                cov_prior_frames: Some(3.0),
            },
            max_models: Some(marionette_protocol::table::MAX_MODELS),
            ..LearnerConfig::paper()
        }
    }
}
