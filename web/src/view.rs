//! The memory as the side panel shows it: every concept with its LTM prototypes and WM exemplars as the
//! paths their models generate, the WM/LTM counts after each demonstration of the session (the paper's
//! Figure 6) and the punishments so far.

use serde::Serialize;

use marionette_host::hmm::GaussianHmm;
use marionette_host::learner::{ConceptId, Memory, ModelKind};
use marionette_host::motor::perform::{concept_hmm, target_path};

/// One model, drawn.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ModelView {
    /// The model's id.
    pub id: u32,
    /// Demonstrations it was built from.
    pub demos: usize,
    /// The path it generates (data pixels, from the origin).
    pub path: Vec<[f32; 2]>,
}

/// One concept.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ConceptView {
    /// Its id.
    pub id: u32,
    /// Its name.
    pub name: String,
    /// LTM prototypes.
    pub prototypes: Vec<ModelView>,
    /// WM exemplars.
    pub exemplars: Vec<ModelView>,
}

/// The panel.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MemoryView {
    /// Concepts in order of creation.
    pub concepts: Vec<ConceptView>,
    /// `[WM, LTM]` at the session's start and after each demonstration learned since.
    pub history: Vec<[usize; 2]>,
    /// Punishments given in this session.
    pub punishments: usize,
    /// Demonstrations the memory has learned in all.
    pub demos_seen: u64,
}

/// The path `hmm` generates, in single precision (enough to draw; a tenth of the bytes on the wire).
pub fn path_of(hmm: &GaussianHmm) -> Vec<[f32; 2]> {
    target_path(hmm)
        .iter()
        .map(|p| [p[0] as f32, p[1] as f32])
        .collect()
}

/// The path of the model a concept is performed from (its largest prototype, else exemplar).
pub fn concept_path(memory: &Memory, concept: ConceptId) -> Vec<[f32; 2]> {
    concept_hmm(memory, concept)
        .map(path_of)
        .unwrap_or_default()
}

/// The panel of `memory`.
pub fn memory_view(memory: &Memory, history: &[[usize; 2]], punishments: usize) -> MemoryView {
    let models = |concept: ConceptId, kind: ModelKind| {
        memory
            .models
            .iter()
            .filter(|m| m.concept == concept && m.kind == kind)
            .map(|m| ModelView {
                id: m.id,
                demos: m.demos.len(),
                path: path_of(&m.hmm),
            })
            .collect()
    };
    MemoryView {
        concepts: memory
            .concepts
            .iter()
            .map(|c| ConceptView {
                id: c.id,
                name: c.name.clone(),
                prototypes: models(c.id, ModelKind::Prototype),
                exemplars: models(c.id, ModelKind::Exemplar),
            })
            .collect(),
        history: history.to_vec(),
        punishments,
        demos_seen: memory.demos_seen,
    }
}
