//! The recording of a live session: every demonstration, once judged, appended to a JSON Lines file in the
//! project's form (so `eval` and `teach` read it). Append only: an existing file must already be a
//! recording (demos in the JSON Lines form, or empty); the only line ever removed is the last one, and only
//! when it is the demo an undo took back.

use std::collections::HashSet;
use std::fs::OpenOptions;
use std::io::Write;
use std::path::{Path, PathBuf};

use crate::data::{jsonl, Demo};

/// A recording that cannot be read or written.
#[derive(Debug, thiserror::Error)]
#[error("recording {}: {why}", path.display())]
pub struct RecordError {
    /// The file.
    pub path: PathBuf,
    /// What is wrong.
    pub why: String,
    /// The error underneath, when another layer found it.
    #[source]
    pub source: Option<RecordCause>,
}

/// The error underneath a [`RecordError`].
#[derive(Debug, thiserror::Error)]
pub enum RecordCause {
    /// The OS could not read or write the file.
    #[error(transparent)]
    Io(#[from] std::io::Error),
    /// What the file holds is not demonstrations.
    #[error(transparent)]
    Data(#[from] Box<crate::data::DataError>),
    /// A demonstration could not be encoded.
    #[error(transparent)]
    Json(#[from] serde_json::Error),
}

/// An open recording.
#[derive(Debug)]
pub struct Recording {
    path: PathBuf,
    ids: HashSet<String>,
}

impl Recording {
    /// Opens `path` for appending: created when missing; refused, untouched, when it holds anything but
    /// demonstrations in the JSON Lines form. A last line cut by a crash (no newline, not a demo) is cut off.
    pub fn open(path: &Path) -> Result<Self, RecordError> {
        let err = |why: String| RecordError {
            path: path.into(),
            why,
            source: None,
        };
        let caused = |why: &str, cause: RecordCause| RecordError {
            path: path.into(),
            why: why.into(),
            source: Some(cause),
        };
        let bytes = match std::fs::read(path) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Vec::new(),
            Err(e) => return Err(caused("reading", e.into())),
        };
        let whole = bytes.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
        let tail = bytes[whole..].trim_ascii();
        let cut = !tail.is_empty() && serde_json::from_slice::<Demo>(tail).is_err();
        let kept = if cut { &bytes[..whole] } else { &bytes[..] };
        let ids = if kept.iter().all(u8::is_ascii_whitespace) {
            HashSet::new()
        } else {
            let text = std::str::from_utf8(kept)
                .map_err(|_| err("not a recording: not UTF-8 text".into()))?;
            jsonl::parse(path, text)
                .map_err(|e| caused("not a recording of demonstrations", Box::new(e).into()))?
                .into_iter()
                .map(|d| d.id)
                .collect()
        };
        if cut {
            OpenOptions::new()
                .write(true)
                .open(path)
                .and_then(|f| f.set_len(whole as u64).and_then(|()| f.sync_data()))
                .map_err(|e| caused("cutting a crash's half-written line", e.into()))?;
        }
        Ok(Recording {
            path: path.into(),
            ids,
        })
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn err(&self, why: impl Into<String>) -> RecordError {
        RecordError {
            path: self.path.clone(),
            why: why.into(),
            source: None,
        }
    }

    fn caused(&self, why: &str) -> impl Fn(std::io::Error) -> RecordError + '_ {
        let why = why.to_string();
        move |e| RecordError {
            path: self.path.clone(),
            why: why.clone(),
            source: Some(e.into()),
        }
    }

    /// Appends one demonstration as a line and syncs it; an id the file already holds is refused.
    pub fn append(&mut self, demo: &Demo) -> Result<(), RecordError> {
        if self.ids.contains(&demo.id) {
            return Err(self.err(format!("already holds a demo {:?}", demo.id)));
        }
        let mut line = serde_json::to_vec(demo).map_err(|e| RecordError {
            source: Some(e.into()),
            ..self.err("encoding the demonstration")
        })?;
        line.push(b'\n');
        let mut f = OpenOptions::new()
            .create(true)
            .append(true)
            .open(&self.path)
            .map_err(self.caused("opening"))?;
        // A line cut by a crash is completed by a newline first, so this one stays readable.
        let len = f.metadata().map_err(self.caused("reading"))?.len();
        if len > 0 && self.last_byte()? != Some(b'\n') {
            line.insert(0, b'\n');
        }
        f.write_all(&line)
            .and_then(|()| f.sync_data())
            .map_err(self.caused("appending"))?;
        self.ids.insert(demo.id.clone());
        Ok(())
    }

    fn last_byte(&self) -> Result<Option<u8>, RecordError> {
        let bytes = std::fs::read(&self.path).map_err(self.caused("reading"))?;
        Ok(bytes.last().copied())
    }

    /// The last line's bytes and where it starts, when the file has one.
    fn last_line(&self) -> Result<Option<(usize, Vec<u8>)>, RecordError> {
        let bytes = match std::fs::read(&self.path) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(self.caused("reading")(e)),
        };
        let body = bytes.trim_ascii_end();
        if body.is_empty() {
            return Ok(None);
        }
        let start = body.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
        Ok(Some((start, body[start..].to_vec())))
    }

    /// The id of the last demonstration in the file (a line cut by a crash has none).
    pub fn last_id(&self) -> Result<Option<String>, RecordError> {
        Ok(self
            .last_line()?
            .and_then(|(_, l)| serde_json::from_slice::<Demo>(&l).ok())
            .map(|d| d.id))
    }

    /// Removes the last line when it is the demo `id` (an undo); anything else is left as it is.
    pub fn remove_last(&mut self, id: &str) -> Result<(), RecordError> {
        let Some((start, line)) = self.last_line()? else {
            return Ok(());
        };
        if serde_json::from_slice::<Demo>(&line).is_ok_and(|d| d.id == id) {
            let f = OpenOptions::new()
                .write(true)
                .open(&self.path)
                .map_err(self.caused("opening"))?;
            f.set_len(start as u64)
                .and_then(|()| f.sync_data())
                .map_err(self.caused("removing the last line"))?;
            self.ids.remove(id);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::Point;

    fn demo(id: &str) -> Demo {
        Demo {
            id: id.into(),
            subject: Some("s1".into()),
            label: "tick".into(),
            concept: "tick".into(),
            points: (0..3)
                .map(|i| Point {
                    x: i as f64 * 2.0,
                    y: 1.0,
                    t_ms: Some(i as f64 * 12.0),
                })
                .collect(),
        }
    }

    #[test]
    fn appends_what_eval_reads_and_an_undo_removes_only_its_own_line() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.jsonl");
        let mut r = Recording::open(&path).unwrap();
        r.append(&demo("a")).unwrap();
        r.append(&demo("b")).unwrap();
        assert!(r.append(&demo("a")).is_err(), "ids stay unique");
        assert_eq!(r.last_id().unwrap().as_deref(), Some("b"));
        r.remove_last("a").unwrap();
        assert_eq!(jsonl::load(&path).unwrap().len(), 2, "not the last line");
        r.remove_last("b").unwrap();
        assert_eq!(jsonl::load(&path).unwrap(), vec![demo("a")]);
        // Reopened, the file is a recording and goes on.
        let mut r = Recording::open(&path).unwrap();
        r.append(&demo("b")).unwrap();
        assert_eq!(jsonl::load(&path).unwrap(), vec![demo("a"), demo("b")]);
    }

    #[test]
    fn a_file_that_is_not_a_recording_is_refused_and_left_alone() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("notes.txt");
        std::fs::write(&path, "my notes\n").unwrap();
        let e = Recording::open(&path).unwrap_err();
        assert!(e.to_string().contains("not a recording"), "{e}");
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "my notes\n");
    }

    #[test]
    fn a_line_cut_by_a_crash_is_cut_off_when_reopened() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.jsonl");
        let mut r = Recording::open(&path).unwrap();
        r.append(&demo("a")).unwrap();
        let mut f = OpenOptions::new().append(true).open(&path).unwrap();
        f.write_all(b"{\"id\":\"b\",\"lab").unwrap();
        assert_eq!(r.last_id().unwrap(), None);
        let mut r = Recording::open(&path).unwrap();
        r.append(&demo("c")).unwrap();
        assert_eq!(jsonl::load(&path).unwrap(), vec![demo("a"), demo("c")]);
    }
}
