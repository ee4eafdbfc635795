//! The recall decision: from each model's log-likelihood of a demonstration and the calibration the model
//! table carries, the concept recognised (or none) and by how much. One function for both sides of the
//! link: the firmware's `Ranking` and early `Guess` and the host's recall call [`decide`], so they agree by
//! construction.
//!
//! * A model's **calibrated score** is `(norm_p(ll, T) - offset) / scale`, where `norm_p` is the raw
//!   log-likelihood, `ll / T` or `ll / sqrt(T)` ([`ScoreNorm`]) over `T` frames (`T` counts as 1 when 0).
//! * The **rule** ([`RecallRule`]) says which models compete: the paper's (the best prototype if any
//!   prototype is loaded, else the best exemplar) or every model.
//! * The best competing model (highest calibrated score; ties: lower model id) names the concept; the
//!   **margin** is its calibrated score minus the best score of a competing model of another concept
//!   (`+inf` when no other concept competes, `0` when no model does).
//! * With **rejection** on (the table's flag), the concept is not recognised when the best model's
//!   calibrated score is below that model's threshold.

use serde::{Deserialize, Serialize};

use crate::message::ModelKind;

/// Which models compete in recall (byte 12 of the model table).
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum RecallRule {
    /// The paper's section 4.3: the best LTM prototype if any prototype is loaded, else the best WM
    /// exemplar.
    #[default]
    Paper,
    /// The best of every model, prototypes and exemplars alike.
    AllModels,
}

impl RecallRule {
    /// The rule's byte in a model table.
    pub const fn byte(self) -> u8 {
        match self {
            Self::Paper => 0,
            Self::AllModels => 1,
        }
    }

    /// The rule of a table byte; `None` for an unknown one.
    pub const fn from_byte(b: u8) -> Option<Self> {
        match b {
            0 => Some(Self::Paper),
            1 => Some(Self::AllModels),
            _ => None,
        }
    }
}

/// The recall settings of a model table: the rule and whether rejection thresholds apply (flags bit 0).
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct RecallConfig {
    /// Which models compete.
    pub rule: RecallRule,
    /// The models' rejection thresholds apply: the device may answer "none of the concepts".
    pub reject: bool,
}

/// How a log-likelihood is normalised by the demonstration's length `T` before calibration (byte 25 of a
/// model record).
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum ScoreNorm {
    /// The log-likelihood itself.
    Raw,
    /// `ll / T`: per frame.
    #[default]
    PerFrame,
    /// `ll / sqrt(T)`.
    PerSqrtFrame,
}

impl ScoreNorm {
    /// The normalisation's byte in a model record.
    pub const fn byte(self) -> u8 {
        match self {
            Self::Raw => 0,
            Self::PerFrame => 1,
            Self::PerSqrtFrame => 2,
        }
    }

    /// The normalisation of a record byte; `None` for an unknown one.
    pub const fn from_byte(b: u8) -> Option<Self> {
        match b {
            0 => Some(Self::Raw),
            1 => Some(Self::PerFrame),
            2 => Some(Self::PerSqrtFrame),
            _ => None,
        }
    }

    /// `ll` normalised over `frames` frames (0 frames count as 1).
    pub fn apply(self, ll: f32, frames: u32) -> f32 {
        let t = frames.max(1) as f32;
        match self {
            Self::Raw => ll,
            Self::PerFrame => ll / t,
            Self::PerSqrtFrame => ll / libm::sqrtf(t),
        }
    }
}

/// A model's calibration, as its model record carries it (bytes 25..40).
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq)]
pub struct Calibration {
    /// The normalisation by the demonstration's length.
    pub norm: ScoreNorm,
    /// Subtracted from the normalised log-likelihood (finite).
    pub offset: f32,
    /// Divides it then (finite, > 0).
    pub scale: f32,
    /// A calibrated score below it means "not this model" (finite, or `-inf`: never rejects).
    pub reject_below: f32,
}

impl Calibration {
    /// Per-frame log-likelihood, no offset, unit scale, never rejects: the writer's default.
    pub const DEFAULT: Self = Self {
        norm: ScoreNorm::PerFrame,
        offset: 0.0,
        scale: 1.0,
        reject_below: f32::NEG_INFINITY,
    };

    /// The calibrated score of log-likelihood `ll` over `frames` frames.
    pub fn score(&self, ll: f32, frames: u32) -> f32 {
        (self.norm.apply(ll, frames) - self.offset) / self.scale
    }

    /// True when every field is in range: offset finite, scale finite and positive, threshold finite or
    /// `-inf`.
    pub fn is_valid(&self) -> bool {
        self.offset.is_finite()
            && self.scale.is_finite()
            && self.scale > 0.0
            && (self.reject_below.is_finite() || self.reject_below == f32::NEG_INFINITY)
    }
}

impl Default for Calibration {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// One model's part in a decision.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    /// Model id (breaks ties: lower first).
    pub model_id: u16,
    /// Prototype or exemplar.
    pub kind: ModelKind,
    /// Its concept.
    pub concept_id: u16,
    /// Its calibration.
    pub calibration: Calibration,
    /// log P(frames | model).
    pub log_likelihood: f32,
}

/// What recall decided.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    /// Position (in the candidates' order) of the best competing model; `None` when there is no model.
    pub best: Option<usize>,
    /// Its calibrated score (`-inf` when there is no model).
    pub score: f32,
    /// Its concept, rejected or not.
    pub concept: Option<u16>,
    /// The concept recognised: `None` when there is no model or the best one rejects the demonstration.
    pub recognized: Option<u16>,
    /// The best concept's calibrated score minus the best of another competing concept (`+inf` when no
    /// other concept competes, 0 when no model does).
    pub margin: f32,
}

/// NaN sorts below everything (a validated table and a finite demonstration never give one).
fn key(s: f32) -> f32 {
    if s.is_nan() {
        f32::NEG_INFINITY
    } else {
        s
    }
}

/// The best model so far among some of the candidates, and the best score of another concept.
#[derive(Clone, Copy)]
struct Leader {
    /// Position, calibrated score, model id, concept, rejection threshold.
    best: Option<(usize, f32, u16, u16, f32)>,
    other: f32,
}

impl Leader {
    const NONE: Self = Self {
        best: None,
        other: f32::NEG_INFINITY,
    };

    fn offer(&mut self, at: usize, score: f32, c: &Candidate) {
        let s = key(score);
        let entry = (at, s, c.model_id, c.concept_id, c.calibration.reject_below);
        match self.best {
            None => self.best = Some(entry),
            Some((_, bs, bid, bc, _)) => {
                if s > bs || (s == bs && c.model_id < bid) {
                    if c.concept_id != bc {
                        self.other = bs;
                    }
                    self.best = Some(entry);
                } else if c.concept_id != bc && s > self.other {
                    self.other = s;
                }
            }
        }
    }
}

/// Decides recall over `frames` frames: which model and concept the table's rule picks, whether its
/// threshold rejects the demonstration, and the margin. One pass, no allocation.
pub fn decide(
    config: RecallConfig,
    frames: u32,
    candidates: impl IntoIterator<Item = Candidate>,
) -> Decision {
    let mut all = Leader::NONE;
    let mut prototypes = Leader::NONE;
    for (at, c) in candidates.into_iter().enumerate() {
        let s = c.calibration.score(c.log_likelihood, frames);
        all.offer(at, s, &c);
        if c.kind == ModelKind::Prototype {
            prototypes.offer(at, s, &c);
        }
    }
    let leader = match config.rule {
        RecallRule::Paper if prototypes.best.is_some() => prototypes,
        _ => all,
    };
    match leader.best {
        None => Decision {
            best: None,
            score: f32::NEG_INFINITY,
            concept: None,
            recognized: None,
            margin: 0.0,
        },
        Some((at, score, _, concept, threshold)) => {
            let rejected = config.reject && score < threshold;
            Decision {
                best: Some(at),
                score,
                concept: Some(concept),
                recognized: (!rejected).then_some(concept),
                margin: if leader.other == f32::NEG_INFINITY {
                    f32::INFINITY
                } else {
                    score - leader.other
                },
            }
        }
    }
}
