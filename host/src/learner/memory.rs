//! The learner's memory: concepts, WM exemplars and LTM prototypes, and its versioned file.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::ids::{ConceptId, ModelId};
use super::{LearnerConfig, LlMin};
use crate::data::FeatureConfig;
use crate::hmm::{GaussianHmm, Sequence};

/// Where a model lives.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum ModelKind {
    /// An HMM of one demo, in working memory.
    Exemplar,
    /// An HMM consolidated from several demos, in long-term memory.
    Prototype,
}

/// An exemplar or prototype.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Model {
    /// Its id.
    pub id: ModelId,
    /// Exemplar (WM) or prototype (LTM).
    pub kind: ModelKind,
    /// The concept it belongs to.
    pub concept: ConceptId,
    /// The HMM.
    pub hmm: GaussianHmm,
    /// The feature sequences it was built from (one for an exemplar).
    pub demos: Vec<Sequence>,
    /// The lowest log-likelihood of its own demos, per demo and per frame.
    pub ll_min: (f64, f64),
    /// Bumped each time the model changes (so that a device's copy can be kept current).
    pub revision: u32,
}

impl Model {
    /// The ll_min threshold in the form `mode` compares.
    pub fn threshold(&self, mode: LlMin) -> f64 {
        match mode {
            LlMin::PerDemo => self.ll_min.0,
            LlMin::PerFrame => self.ll_min.1,
        }
    }

    /// Recomputes ll_min from the model's own demos.
    pub fn refresh_ll_min(&mut self) {
        let mut lo = (f64::INFINITY, f64::INFINITY);
        let demos: Vec<&Sequence> = self.demos.iter().collect();
        for (d, ll) in self.demos.iter().zip(self.hmm.log_likelihoods(&demos)) {
            lo.0 = lo.0.min(ll);
            lo.1 = lo.1.min(ll / d.len().max(1) as f64);
        }
        self.ll_min = lo;
    }
}

/// A concept: a name (given by the teacher, opaque to the learner) and, later, its motor program.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Concept {
    /// Its id.
    pub id: ConceptId,
    /// What the teacher called it.
    pub name: String,
}

/// Everything the learner knows.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Memory {
    /// The configuration it was learned with.
    pub config: LearnerConfig,
    /// The perception it was taught with: every stroke recalled by it or taught to it further becomes
    /// frames this way (files written before it was recorded were taught with [`FeatureConfig::paper`]).
    #[serde(default = "FeatureConfig::paper")]
    pub features: FeatureConfig,
    /// Concepts in order of creation.
    pub concepts: Vec<Concept>,
    /// Exemplars and prototypes in order of creation.
    pub models: Vec<Model>,
    /// Demonstrations learned so far.
    pub demos_seen: u64,
    /// Motor programs made by babbling (absent from files written before babbling, or without any).
    #[serde(default, skip_serializing_if = "crate::motor::MotorMemory::is_empty")]
    pub motor: crate::motor::MotorMemory,
    /// Rejection, when the memory rejects (`teach --reject`): every model table written from it carries its
    /// concepts' thresholds calibrated with these settings, so the device may answer "none of the
    /// concepts" (absent: it always names one).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reject: Option<super::reject::RejectConfig>,
    pub(crate) next_model: ModelId,
    pub(crate) next_concept: ConceptId,
    pub(crate) rng: rand_chacha::ChaCha8Rng,
}

/// A memory file that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum MemoryError {
    /// Reading or writing failed.
    #[error("{path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// Not JSON, so not a marionette memory file at all.
    #[error("{path}: not a marionette memory file (not JSON)")]
    NotJson {
        /// The file.
        path: PathBuf,
        /// Where the JSON parser stopped.
        #[source]
        source: serde_json::Error,
    },
    /// JSON, but not a marionette memory file.
    #[error("{path}: not a marionette memory file ({why})")]
    Foreign {
        /// The file.
        path: PathBuf,
        /// What gave it away.
        why: String,
    },
    /// A memory file of another format version.
    #[error("{path}: memory format version {found}, this build reads version {expected}")]
    Version {
        /// The file.
        path: PathBuf,
        /// Its version.
        found: u64,
        /// Ours.
        expected: u64,
    },
    /// The right kind of file, but damaged: its cross-references or checksum do not hold.
    #[error("{path}: corrupt memory file: {why}")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        why: String,
    },
    /// The right kind of file, but its JSON does not read as a memory (cut short, or a model that fails
    /// its own checks).
    #[error("{path}: corrupt memory file")]
    CorruptJson {
        /// The file.
        path: PathBuf,
        /// What the parser or the model's check said.
        #[source]
        source: serde_json::Error,
    },
}

const FORMAT: &str = "marionette-memory";
/// The version of the memory file format this build writes.
pub const VERSION: u64 = 1;

#[derive(Serialize)]
struct FileOut<'a, M: Serialize> {
    format: &'a str,
    version: u64,
    checksum: String,
    memory: &'a M,
}

#[derive(Deserialize)]
struct Header {
    format: Option<String>,
    version: Option<u64>,
}

#[derive(Deserialize)]
struct FileIn {
    checksum: String,
    memory: serde_json::Value,
}

fn checksum(v: &serde_json::Value) -> String {
    // CRC-32 (IEEE) of the canonical JSON of the memory: catches edits and damage that still parse.
    let bytes = serde_json::to_vec(v).expect("a JSON value serialises");
    format!("{:08x}", crc32(&bytes))
}

/// Bitwise CRC-32 (IEEE 802.3); a few lines, not worth a dependency for one checksum per file.
fn crc32(bytes: &[u8]) -> u32 {
    let mut crc = !0u32;
    for &b in bytes {
        crc ^= b as u32;
        for _ in 0..8 {
            crc = if crc & 1 != 0 {
                (crc >> 1) ^ 0xEDB8_8320
            } else {
                crc >> 1
            };
        }
    }
    !crc
}

impl Memory {
    /// An empty memory with the default perception of its rules ([`LearnerConfig::default_features`]);
    /// `seed` drives every random choice the learner makes.
    pub fn new(config: LearnerConfig, seed: u64) -> Self {
        let features = config.default_features();
        Memory::with_features(config, features, seed)
    }

    /// An empty memory that perceives strokes with `features`.
    pub fn with_features(config: LearnerConfig, features: FeatureConfig, seed: u64) -> Self {
        use rand::SeedableRng;
        Memory {
            config,
            features,
            concepts: Vec::new(),
            models: Vec::new(),
            demos_seen: 0,
            motor: Default::default(),
            reject: None,
            next_model: 1,
            next_concept: 1,
            rng: rand_chacha::ChaCha8Rng::seed_from_u64(seed),
        }
    }

    /// The models of one kind.
    pub fn of_kind(&self, kind: ModelKind) -> impl Iterator<Item = &Model> {
        self.models.iter().filter(move |m| m.kind == kind)
    }

    /// Number of WM exemplars.
    pub fn wm_size(&self) -> usize {
        self.of_kind(ModelKind::Exemplar).count()
    }

    /// Number of LTM prototypes.
    pub fn ltm_size(&self) -> usize {
        self.of_kind(ModelKind::Prototype).count()
    }

    /// A model by id.
    pub fn model(&self, id: ModelId) -> Option<&Model> {
        self.models.iter().find(|m| m.id == id)
    }

    /// A concept by id.
    pub fn concept(&self, id: ConceptId) -> Option<&Concept> {
        self.concepts.iter().find(|c| c.id == id)
    }

    /// Saves to `path` atomically (a crash leaves the old file or the new one, never half of one).
    pub fn save(&self, path: &Path) -> Result<(), MemoryError> {
        let value = serde_json::to_value(self).expect("memory serialises");
        let out = FileOut {
            format: FORMAT,
            version: VERSION,
            checksum: checksum(&value),
            memory: self,
        };
        let bytes = serde_json::to_vec(&out).expect("memory serialises");
        crate::fsutil::write_atomic(path, &bytes).map_err(|source| MemoryError::Io {
            path: path.into(),
            source,
        })
    }

    /// The bytes of a memory file holding `memory` (a memory as a JSON value): format, version, checksum.
    pub fn file_bytes(memory: &serde_json::Value) -> Vec<u8> {
        let out = FileOut {
            format: FORMAT,
            version: VERSION,
            checksum: checksum(memory),
            memory,
        };
        serde_json::to_vec(&out).expect("memory serialises")
    }

    /// Loads a memory saved by [`Memory::save`], refusing foreign, other-version and damaged files.
    pub fn load(path: &Path) -> Result<Memory, MemoryError> {
        let bytes = std::fs::read(path).map_err(|source| MemoryError::Io {
            path: path.into(),
            source,
        })?;
        Memory::parse(path, &bytes)
    }

    /// Reads the bytes of a memory file; `path` names it in errors.
    pub fn parse(path: &Path, bytes: &[u8]) -> Result<Memory, MemoryError> {
        let p = || path.to_path_buf();
        // `save` writes the format first, so a damaged file of ours still shows it in its first bytes.
        let ours = bytes.starts_with(format!("{{\"format\":\"{FORMAT}\"").as_bytes());
        let header: Header = serde_json::from_slice(bytes).map_err(|source| {
            if ours {
                MemoryError::CorruptJson { path: p(), source }
            } else {
                MemoryError::NotJson { path: p(), source }
            }
        })?;
        if header.format.as_deref() != Some(FORMAT) {
            let why = match header.format {
                Some(f) => format!("format is {f:?}"),
                None => "no \"format\" field".into(),
            };
            return Err(MemoryError::Foreign { path: p(), why });
        }
        match header.version {
            Some(VERSION) => {}
            Some(found) => {
                return Err(MemoryError::Version {
                    path: p(),
                    found,
                    expected: VERSION,
                })
            }
            None => {
                return Err(MemoryError::Corrupt {
                    path: p(),
                    why: "no version".into(),
                })
            }
        }
        let file: FileIn = serde_json::from_slice(bytes)
            .map_err(|source| MemoryError::CorruptJson { path: p(), source })?;
        let sum = checksum(&file.memory);
        if sum != file.checksum {
            return Err(MemoryError::Corrupt {
                path: p(),
                why: format!("checksum {sum} does not match the stored {}", file.checksum),
            });
        }
        let mem: Memory = serde_json::from_value(file.memory)
            .map_err(|source| MemoryError::CorruptJson { path: p(), source })?;
        mem.check()
            .map_err(|why| MemoryError::Corrupt { path: p(), why })?;
        Ok(mem)
    }

    /// Cross-references that serde cannot check.
    fn check(&self) -> Result<(), String> {
        let dim = self.models.first().map(|m| m.hmm.dim());
        for m in &self.models {
            if Some(m.hmm.dim()) != dim {
                return Err(format!(
                    "model {} has dimension {}, model {} has {}",
                    m.id,
                    m.hmm.dim(),
                    self.models[0].id,
                    dim.unwrap_or(0)
                ));
            }
            if let Some(d) = m.demos.iter().find(|d| d.dim() != m.hmm.dim()) {
                return Err(format!(
                    "model {} of dimension {} keeps a demo of dimension {}",
                    m.id,
                    m.hmm.dim(),
                    d.dim()
                ));
            }
            if self.concept(m.concept).is_none() {
                return Err(format!(
                    "model {} names concept {} which does not exist",
                    m.id, m.concept
                ));
            }
            if m.id >= self.next_model {
                return Err(format!(
                    "model id {} is not below the next id {}",
                    m.id, self.next_model
                ));
            }
            if m.demos.is_empty() {
                return Err(format!("model {} keeps no demos", m.id));
            }
        }
        if let Some(c) = self.concepts.iter().find(|c| c.id >= self.next_concept) {
            return Err(format!(
                "concept id {} is not below the next id {}",
                c.id, self.next_concept
            ));
        }
        Ok(())
    }
}
