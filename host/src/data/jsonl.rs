//! The project's JSON Lines form: one demonstration per line.

use std::collections::HashSet;
use std::fs;
use std::path::Path;

use serde::Deserialize;

use super::{DataError, Demo, Point};

/// A line as written; `concept` is optional.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Line {
    id: String,
    #[serde(default)]
    subject: Option<String>,
    label: String,
    #[serde(default)]
    concept: Option<String>,
    points: Vec<Point>,
}

/// Parses JSON Lines text; blank lines are skipped, ids must be unique.
pub fn parse(path: &Path, text: &str) -> Result<Vec<Demo>, DataError> {
    let mut demos = Vec::new();
    let mut seen = HashSet::new();
    for (i, raw) in text.lines().enumerate() {
        let line_no = i + 1;
        if raw.trim().is_empty() {
            continue;
        }
        let l: Line = serde_json::from_str(raw)
            .map_err(|e| DataError::caused(path, Some(line_no), "not a demonstration", e))?;
        let demo = Demo {
            concept: l.concept.unwrap_or_else(|| l.label.clone()),
            id: l.id,
            subject: l.subject,
            label: l.label,
            points: l.points,
        };
        demo.validate()
            .map_err(|e| DataError::new(path, Some(line_no), e))?;
        if !seen.insert(demo.id.clone()) {
            return Err(DataError::new(
                path,
                Some(line_no),
                format!("duplicate id {:?}", demo.id),
            ));
        }
        demos.push(demo);
    }
    if demos.is_empty() {
        return Err(DataError::new(path, None, "no demonstrations in the file"));
    }
    Ok(demos)
}

/// Reads a JSON Lines file.
pub fn load(path: &Path) -> Result<Vec<Demo>, DataError> {
    let text = fs::read_to_string(path).map_err(|e| DataError::caused(path, None, "reading", e))?;
    parse(path, &text)
}

/// Writes demonstrations as JSON Lines (atomically: a temporary file renamed into place).
pub fn save(path: &Path, demos: &[Demo]) -> Result<(), DataError> {
    let mut out = Vec::new();
    for d in demos {
        serde_json::to_writer(&mut out, d)
            .map_err(|e| DataError::caused(path, None, "encoding a demonstration", e))?;
        out.push(b'\n');
    }
    crate::fsutil::write_atomic(path, &out).map_err(|e| DataError::caused(path, None, "writing", e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_timed_and_untimed_points_and_defaults_concept() {
        let text = r#"{"id":"a","label":"v","points":[[0,0,0],[1,2,10]]}
{"id":"b","subject":"s1","label":"v","concept":"chevron","points":[[0,0],[1,2],[3,3]]}"#;
        let d = parse(Path::new("x.jsonl"), text).unwrap();
        assert_eq!(d[0].concept, "v");
        assert_eq!(d[1].concept, "chevron");
        assert_eq!(
            d[1].points[2],
            Point {
                x: 3.0,
                y: 3.0,
                t_ms: None
            }
        );
        assert_eq!(d[0].points[1].t_ms, Some(10.0));
    }

    #[test]
    fn errors_name_the_file_and_line_and_what_is_wrong() {
        let cases = [
            ("{\"id\":\"a\",\"label\":\"v\",\"points\":[[0,0,0],[1,2,10]]}\n{oops", 2, "key must be a string"),
            ("{\"id\":\"a\",\"label\":\"v\",\"points\":[[0,0,0]]}", 1, "needs at least 2"),
            ("{\"id\":\"a\",\"label\":\"v\",\"points\":[[0,0,5],[1,2,1]]}", 1, "goes backwards"),
            ("{\"id\":\"a\",\"label\":\"v\",\"points\":[[0,0,5],[1,2]]}", 1, "some points have a time"),
            ("{\"id\":\"a\",\"label\":\"v\",\"points\":[[0,0,0,0],[1,2]]}", 1, "got 4 numbers"),
            ("{\"id\":\"a\",\"label\":\"v\",\"points\":[[0,0],[1,2]]}\n\n{\"id\":\"a\",\"label\":\"v\",\"points\":[[0,0],[1,2]]}", 3, "duplicate id"),
            ("{\"id\":\"a\",\"lable\":\"v\",\"points\":[[0,0],[1,2]]}", 1, "unknown field"),
            // Finite but extreme: the displacement would overflow, or its square the covariances.
            ("{\"id\":\"a\",\"label\":\"v\",\"points\":[[1.7e308,0],[-1.7e308,0]]}", 1, "x = 1.7e308 is beyond ±1e7 pixels (MAX_COORDINATE)"),
            ("{\"id\":\"a\",\"label\":\"v\",\"points\":[[0,0],[0,1e300],[0,0]]}", 1, "demo \"a\" point 1: y = 1e300"),
        ];
        for (text, line, what) in cases {
            let e = parse(Path::new("demos.jsonl"), text).unwrap_err();
            assert_eq!(e.line, Some(line), "{e}");
            // The message with its cause (the JSON parser's), as the command line prints it.
            let msg = match std::error::Error::source(&e) {
                Some(cause) => format!("{e}: {cause}"),
                None => e.to_string(),
            };
            assert!(
                msg.starts_with(&format!("demos.jsonl:{line}: ")) && msg.contains(what),
                "{msg}"
            );
        }
        let e = parse(Path::new("empty.jsonl"), "\n\n").unwrap_err();
        assert!(e.to_string().contains("no demonstrations"));
    }

    #[test]
    fn save_then_load_round_trips() {
        let dir = tempfile::tempdir().unwrap();
        let text = r#"{"id":"b","subject":"s1","label":"v","concept":"chevron","points":[[0,0,0],[1,2.5,3]]}"#;
        let d = parse(Path::new("x"), text).unwrap();
        let p = dir.path().join("out.jsonl");
        save(&p, &d).unwrap();
        assert_eq!(load(&p).unwrap(), d);
    }
}
