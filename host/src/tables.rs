//! The tables the device is sent: the learner's models (LTM prototypes and WM exemplars, both scored) with
//! their concepts' names, in the f32 form of `marionette_protocol::table`, and the recall rule and
//! calibrations the device decides with (`marionette_protocol::recall`, the same decision as the host's).
//! The link client gives each table its sequence and tag when it uploads it.

use marionette_protocol::message::{Capacities, ModelKind as WireKind};
use marionette_protocol::recall::{Calibration, RecallConfig};
use marionette_protocol::table::{model_table_with, ModelSpec, TableOptions};

use crate::hmm::GaussianHmm;
use crate::learner::reject::{self, Thresholds};
use crate::learner::{Memory, Model, ModelKind};

/// The f32 arrays of one model, owned (a [`ModelSpec`] borrows them).
pub struct ModelArrays {
    id: u16,
    kind: WireKind,
    concept_id: u16,
    name: String,
    log_init: Vec<f32>,
    log_trans: Vec<f32>,
    means: Vec<f32>,
    chol: Vec<f32>,
    log_norm: Vec<f32>,
    calibration: Calibration,
}

/// Why a memory cannot become a table.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum TableBuildError {
    /// An id beyond the wire format's 16 bits.
    #[error("{what} id {id} does not fit the device's 16-bit ids")]
    Id {
        /// Model or concept.
        what: &'static str,
        /// The id.
        id: u32,
    },
    /// The device cannot hold even every LTM prototype.
    #[error("the device holds {max} models but the memory has {prototypes} LTM prototypes")]
    TooManyPrototypes {
        /// Prototypes in memory.
        prototypes: usize,
        /// The device's capacity.
        max: usize,
    },
    /// The protocol's writer refused the table.
    #[error("the model table is invalid")]
    Table(#[source] marionette_protocol::table::TableError),
}

/// A concept's name as a table holds it: at most 16 bytes (`MAX_NAME`), cut at a character boundary.
pub fn short_name(name: &str) -> String {
    let mut end = name.len().min(marionette_protocol::MAX_NAME);
    while !name.is_char_boundary(end) {
        end -= 1;
    }
    name[..end].to_string()
}

impl ModelArrays {
    /// The device's form of `hmm`.
    pub fn new(id: u16, kind: WireKind, concept_id: u16, name: &str, hmm: &GaussianHmm) -> Self {
        let d = hmm.dim();
        let ln = |p: f64| {
            if p > 0.0 {
                p.ln() as f32
            } else {
                f32::NEG_INFINITY
            }
        };
        let mut chol = Vec::new();
        let mut means = Vec::new();
        for g in hmm.states() {
            means.extend(g.mean().iter().map(|&m| m as f32));
            let u = g.prec_chol();
            for i in 0..d {
                for j in 0..=i {
                    chol.push(u[i * d + j] as f32);
                }
            }
        }
        ModelArrays {
            id,
            kind,
            concept_id,
            name: short_name(name),
            log_init: hmm.start().iter().map(|&p| ln(p)).collect(),
            log_trans: hmm.trans().iter().map(|&p| ln(p)).collect(),
            means,
            chol,
            log_norm: hmm.states().iter().map(|g| g.log_norm() as f32).collect(),
            calibration: Calibration::DEFAULT,
        }
    }

    /// The same model with `calibration` (the default: per-frame log-likelihood, never rejects).
    pub fn with_calibration(mut self, calibration: Calibration) -> Self {
        self.calibration = calibration;
        self
    }

    /// Borrowed as the protocol's writer wants it.
    pub fn spec(&self) -> ModelSpec<'_> {
        ModelSpec {
            id: self.id,
            kind: self.kind,
            concept_id: self.concept_id,
            name: &self.name,
            log_init: &self.log_init,
            log_trans: &self.log_trans,
            means: &self.means,
            chol: &self.chol,
            log_norm: &self.log_norm,
            calibration: self.calibration,
        }
    }
}

/// A model table built from a memory, and what had to be left out.
pub struct BuiltTable {
    /// The table's bytes.
    pub bytes: Vec<u8>,
    /// The models it holds, in table order.
    pub models: Vec<u32>,
    /// Exemplars that did not fit the device (oldest first).
    pub left_out: Vec<u32>,
}

fn to_u16(what: &'static str, id: u32) -> Result<u16, TableBuildError> {
    u16::try_from(id).map_err(|_| TableBuildError::Id { what, id })
}

/// The recall settings the device must decide by to recognise as the host's recall does for `mem`: its
/// learner's rules (`Paper`: prototypes first; `AllModels`: every model), rejection when the memory
/// records it ([`Memory::reject`]).
pub fn recall_config(mem: &Memory) -> RecallConfig {
    reject::recall_config(mem)
}

/// The models of `mem` that a device with `caps` can hold: every LTM prototype, then the most recent WM
/// exemplars that fit (by count and table size); the memory's recall settings ([`recall_config`]). Each
/// model's calibration is the per-frame log-likelihood (which ranks one demonstration's models exactly as
/// the log-likelihood) against its concept's rejection threshold when the memory rejects
/// ([`Thresholds::of_memory`]; `-inf` otherwise), so the device answers as `learner::reject::decide`.
pub fn model_table_for(mem: &Memory, caps: &Capacities) -> Result<BuiltTable, TableBuildError> {
    let thresholds = Thresholds::of_memory(mem);
    model_table_recall(mem, caps, recall_config(mem), |m| {
        thresholds.calibration(m.concept)
    })
}

/// As [`model_table_for`], with the recall rule and rejection flag `recall` and each model's calibration
/// from `calibration`: the device then decides as the host's recall does with the same settings.
pub fn model_table_recall(
    mem: &Memory,
    caps: &Capacities,
    recall: RecallConfig,
    calibration: impl Fn(&Model) -> Calibration,
) -> Result<BuiltTable, TableBuildError> {
    let options = TableOptions {
        recall,
        ..TableOptions::default()
    };
    let model_table = |specs: &[ModelSpec<'_>]| model_table_with(&options, specs);
    let arrays = |m: &Model| -> Result<ModelArrays, TableBuildError> {
        let kind = match m.kind {
            ModelKind::Prototype => WireKind::Prototype,
            ModelKind::Exemplar => WireKind::Exemplar,
        };
        let name = mem.concept(m.concept).map_or("", |c| c.name.as_str());
        Ok(ModelArrays::new(
            to_u16("model", m.id)?,
            kind,
            to_u16("concept", m.concept)?,
            name,
            &m.hmm,
        )
        .with_calibration(calibration(m)))
    };
    let mut chosen: Vec<&Model> = mem.of_kind(ModelKind::Prototype).collect();
    let mut exemplars: Vec<&Model> = mem.of_kind(ModelKind::Exemplar).collect();
    exemplars.sort_by_key(|m| std::cmp::Reverse(m.id));
    let max = caps.max_models as usize;
    if chosen.len() > max {
        return Err(TableBuildError::TooManyPrototypes {
            prototypes: chosen.len(),
            max,
        });
    }
    let mut left_out = Vec::new();
    let mut all: Vec<ModelArrays> = chosen.iter().map(|m| arrays(m)).collect::<Result<_, _>>()?;
    for m in exemplars {
        let a = arrays(m)?;
        all.push(a);
        let fits = all.len() <= max
            && model_table(&all.iter().map(|a| a.spec()).collect::<Vec<_>>())
                .is_ok_and(|t| t.len() <= caps.max_model_table as usize);
        if fits {
            chosen.push(m);
        } else {
            all.pop();
            left_out.push(m.id);
        }
    }
    left_out.reverse();
    let specs: Vec<ModelSpec> = all.iter().map(|a| a.spec()).collect();
    let bytes = model_table(&specs).map_err(TableBuildError::Table)?;
    Ok(BuiltTable {
        bytes,
        models: chosen.iter().map(|m| m.id).collect(),
        left_out,
    })
}
