//! Demonstrations: the JSON Lines form, the $1 XML logs, and the features the learner sees.
//!
//! A [`Demo`] carries `label` (how it was drawn) and `concept` (what it means); only teachers and reports
//! read them. The learner gets [`features::FeatureConfig::extract`]'s output and nothing else.

pub mod dollar_xml;
pub mod features;
pub mod jsonl;

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

pub use features::FeatureConfig;

/// One demonstration: a stroke of hand positions.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Demo {
    /// A unique name, e.g. `s02/medium/check01`.
    pub id: String,
    /// Who drew it, when known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub subject: Option<String>,
    /// The perceptual type: how it was drawn.
    pub label: String,
    /// The meaning the teacher rewards (defaults to `label`).
    pub concept: String,
    /// Positions in pixels (y down), with the time in milliseconds from the first point when recorded.
    pub points: Vec<Point>,
}

/// A position, optionally timestamped.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(into = "Vec<f64>", try_from = "Vec<f64>")]
pub struct Point {
    /// Horizontal pixel position.
    pub x: f64,
    /// Vertical pixel position (down).
    pub y: f64,
    /// Milliseconds from the first point; `None` means points come at a fixed frame rate.
    pub t_ms: Option<f64>,
}

impl From<Point> for Vec<f64> {
    fn from(p: Point) -> Self {
        match p.t_ms {
            Some(t) => vec![p.x, p.y, t],
            None => vec![p.x, p.y],
        }
    }
}

impl TryFrom<Vec<f64>> for Point {
    type Error = String;
    fn try_from(v: Vec<f64>) -> Result<Self, String> {
        match v.as_slice() {
            [x, y] => Ok(Point {
                x: *x,
                y: *y,
                t_ms: None,
            }),
            [x, y, t] => Ok(Point {
                x: *x,
                y: *y,
                t_ms: Some(*t),
            }),
            other => Err(format!(
                "a point is [x, y] or [x, y, t_ms], got {} numbers",
                other.len()
            )),
        }
    }
}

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
}

impl DataError {
    pub(crate) fn new(path: &Path, line: Option<usize>, what: impl Into<String>) -> Self {
        DataError {
            path: path.to_path_buf(),
            line,
            what: what.into(),
        }
    }
}

impl Demo {
    /// Checks what every consumer relies on: at least two points, finite values, and timestamps either on
    /// every point (non-decreasing) or on none.
    pub fn validate(&self) -> Result<(), String> {
        if self.id.is_empty() {
            return Err("empty id".into());
        }
        if self.points.len() < 2 {
            return Err(format!(
                "demo {:?} has {} point(s), needs at least 2",
                self.id,
                self.points.len()
            ));
        }
        let timed = self.points[0].t_ms.is_some();
        let mut last_t = f64::NEG_INFINITY;
        for (i, p) in self.points.iter().enumerate() {
            if !(p.x.is_finite() && p.y.is_finite()) {
                return Err(format!("demo {:?} point {i} is not finite", self.id));
            }
            match (timed, p.t_ms) {
                (true, Some(t)) if t.is_finite() && t >= last_t => last_t = t,
                (true, Some(t)) => {
                    return Err(format!(
                        "demo {:?} point {i}: time {t} ms goes backwards (after {last_t})",
                        self.id
                    ))
                }
                (true, None) | (false, Some(_)) => {
                    return Err(format!(
                        "demo {:?} point {i}: some points have a time and some do not",
                        self.id
                    ))
                }
                (false, None) => {}
            }
        }
        Ok(())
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
