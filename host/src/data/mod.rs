//! Demonstrations: the JSON Lines form, the $1 XML logs, and the features the learner sees.
//!
//! A [`Demo`] carries `label` (how it was drawn) and `concept` (what it means); only teachers and reports
//! read them. The learner gets [`features::FeatureConfig::extract`]'s output and nothing else.

pub mod dollar_xml;
pub mod features;
pub mod jsonl;
pub mod shape;

use std::path::{Path, PathBuf};

pub use features::{FeatureConfig, MAX_FRAMES};
/// The demonstration type lives in its own crate, shared with vision; these are the same types.
pub use marionette_demo::{Demo, Point, MAX_COORDINATE, MAX_POINTS};
pub use shape::{PathShape, ShapeFrames};

/// A problem with an input file, naming where it is.
#[derive(Debug, thiserror::Error)]
#[error("{}{}: {what}", path.display(), line.map(|l| format!(":{l}")).unwrap_or_default())]
pub struct DataError {
    /// The file.
    pub path: PathBuf,
    /// The line (1-based), when the problem has one.
    pub line: Option<usize>,
    /// What is wrong.
    pub what: String,
    /// The error underneath, when another layer found it (the OS, the JSON or XML parser).
    #[source]
    pub source: Option<Box<DataCause>>,
}

/// The error underneath a [`DataError`].
#[derive(Debug, thiserror::Error)]
pub enum DataCause {
    /// The OS could not read or write the file.
    #[error(transparent)]
    Io(#[from] std::io::Error),
    /// Not JSON of a demonstration.
    #[error(transparent)]
    Json(#[from] serde_json::Error),
    /// Not well-formed XML.
    #[error(transparent)]
    Xml(#[from] roxmltree::Error),
}

impl DataError {
    pub(crate) fn new(path: &Path, line: Option<usize>, what: impl Into<String>) -> Self {
        DataError {
            path: path.to_path_buf(),
            line,
            what: what.into(),
            source: None,
        }
    }

    /// What is wrong, and the error underneath that says why.
    pub(crate) fn caused(
        path: &Path,
        line: Option<usize>,
        what: &str,
        cause: impl Into<DataCause>,
    ) -> Self {
        DataError {
            source: Some(Box::new(cause.into())),
            ..Self::new(path, line, what)
        }
    }
}

/// Loads a JSON Lines file, or every `*.xml` $1 log under a folder.
pub fn load(path: &Path) -> Result<Vec<Demo>, DataError> {
    if path.is_dir() {
        dollar_xml::load_dir(path)
    } else {
        jsonl::load(path)
    }
}
