//! The session journal (`MEMORY.journal`): every demonstration, the scores the device reported for it and
//! every answer of the teacher (judgments, names, whether a rejected demo is new) are appended (and synced) before they are acted on, so that a killed session resumes
//! exactly where it was, replaying what the teacher already said instead of asking again.

use std::fs::{File, OpenOptions};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::learner::{ConceptId, ModelId};

/// One line of the journal.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum Entry {
    /// A session began: which data, and how many demos the memory had seen before it.
    Session {
        /// The data file (`live` for demonstrations made during the session).
        data: String,
        /// Demos in it (0 for a live session).
        demos: usize,
        /// `Memory::demos_seen` when the session began.
        start_seen: u64,
    },
    /// The device's log-likelihoods for demo `demo` (index in the data file).
    Scores {
        /// Index in the data file.
        demo: usize,
        /// The demo's id.
        id: String,
        /// `(model, log-likelihood)`.
        scores: Vec<(ModelId, f64)>,
    },
    /// The teacher judged the robot's guess of `concept` for demo `demo`.
    Judgment {
        /// Index in the data file.
        demo: usize,
        /// The concept performed.
        concept: ConceptId,
        /// Reward (true) or punishment.
        reward: bool,
    },
    /// The robot knew none of its concepts in demo `demo` (its memory rejects) and the teacher said
    /// whether it is a new concept (journaled before the answer is acted on, like a judgment).
    Unknown {
        /// Index in the data file.
        demo: usize,
        /// A new concept (no guess follows) or not (the search guesses).
        new: bool,
    },
    /// The teacher named a new concept.
    Name {
        /// Index in the data file.
        demo: usize,
        /// The new concept.
        concept: ConceptId,
        /// Its name.
        name: String,
    },
    /// Babbling made a motor program for a concept while demo `demo` was being learned (journaled as
    /// soon as it is made, so that a resumed session does not babble for it again).
    Motor {
        /// Index in the data file.
        demo: usize,
        /// The program (with its inverse model).
        program: Box<crate::motor::MotorProgram>,
    },
    /// Demo `demo` is learned and the memory saved.
    Learned {
        /// Index in the data file.
        demo: usize,
    },
    /// A live session's demonstration, journaled before anything is done with it (no file holds it).
    Shown {
        /// Index in the live session (never reused, also after an undo).
        demo: usize,
        /// The demonstration as the learner gets it.
        shown: crate::data::Demo,
    },
    /// The teacher took back live demo `demo`: the memory goes back to what it was before it.
    Undone {
        /// Index in the live session.
        demo: usize,
    },
}

impl Entry {
    /// An `Unknown` entry's demo and answer (new concept or not); `None` for the others.
    pub fn unknown(&self) -> Option<(usize, bool)> {
        match self {
            Entry::Unknown { demo, new } => Some((*demo, *new)),
            _ => None,
        }
    }
}

/// An append-only journal file.
pub struct Journal {
    file: File,
    path: PathBuf,
}

/// A journal that cannot be read or written.
#[derive(Debug, thiserror::Error)]
pub enum JournalError {
    /// The file could not be opened, read, written or synced.
    #[error("journal {}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// A line that is not a journal entry (other than a last line cut by a crash).
    #[error("journal {}:{line}", path.display())]
    Entry {
        /// The file.
        path: PathBuf,
        /// The line (1-based).
        line: usize,
        /// Why.
        #[source]
        source: serde_json::Error,
    },
}

impl JournalError {
    fn io(path: &Path) -> impl Fn(std::io::Error) -> Self + '_ {
        move |source| JournalError::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}

impl Journal {
    /// The journal beside a memory file.
    pub fn path_for(memory: &Path) -> PathBuf {
        let mut p = memory.as_os_str().to_owned();
        p.push(".journal");
        PathBuf::from(p)
    }

    /// Opens for appending (creating it when missing). A last line cut by a crash (no newline yet: the
    /// entry was never acknowledged, so nothing acted on it) is cut off first, so that the next entry
    /// starts on a line of its own however often a session is killed mid-write.
    pub fn open(path: &Path) -> Result<Self, JournalError> {
        let err = JournalError::io(path);
        let mut file = OpenOptions::new()
            .create(true)
            .read(true)
            .append(true)
            .open(path)
            .map_err(&err)?;
        let mut bytes = Vec::new();
        file.read_to_end(&mut bytes).map_err(&err)?;
        let whole = bytes.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
        if whole < bytes.len() {
            file.set_len(whole as u64).map_err(&err)?;
            file.sync_data().map_err(&err)?;
        }
        Ok(Journal {
            file,
            path: path.into(),
        })
    }

    /// Appends one entry and syncs it to disk.
    pub fn append(&mut self, e: &Entry) -> Result<(), JournalError> {
        let mut line = serde_json::to_vec(e).expect("journal entries serialise");
        line.push(b'\n');
        self.file
            .write_all(&line)
            .map_err(JournalError::io(&self.path))?;
        self.file.sync_data().map_err(JournalError::io(&self.path))
    }

    /// Every entry of a journal file. A last line cut by a crash is dropped; any other bad line is an error.
    pub fn read(path: &Path) -> Result<Vec<Entry>, JournalError> {
        let bytes = std::fs::read(path).map_err(JournalError::io(path))?;
        Journal::parse(path, &bytes)
    }

    /// Every entry of a journal's bytes; `path` names it in errors. An entry counts once its newline is
    /// written ([`Journal::append`] writes both, then syncs): a last line without one was cut by a crash
    /// and is dropped even when it happens to parse, as [`Journal::open`] drops it before appending.
    pub fn parse(path: &Path, bytes: &[u8]) -> Result<Vec<Entry>, JournalError> {
        let mut lines: Vec<&[u8]> = bytes.split(|&b| b == b'\n').collect();
        // After the last newline: empty, or a cut entry.
        lines.pop();
        let mut out = Vec::new();
        for (i, l) in lines.iter().enumerate() {
            match serde_json::from_slice(l) {
                Ok(e) => out.push(e),
                Err(e) => {
                    return Err(JournalError::Entry {
                        path: path.into(),
                        line: i + 1,
                        source: e,
                    })
                }
            }
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn entries(n: usize) -> Vec<Entry> {
        (0..n)
            .map(|i| Entry::Name {
                demo: i,
                concept: i as ConceptId,
                name: format!("häkchen-{i}"),
            })
            .collect()
    }

    /// Kills during a write, again and again: each cut tail is dropped and the next entry starts a line.
    #[test]
    fn a_journal_cut_mid_line_stays_resumable_however_often_it_happens() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.json.journal");
        let all = entries(6);
        let mut kept = Vec::new();
        for (round, e) in all.iter().enumerate() {
            let mut j = Journal::open(&path).unwrap();
            j.append(e).unwrap();
            kept.push(e.clone());
            drop(j);
            // The kill: half of the next entry, cut inside a multi-byte character on odd rounds.
            let mut line = serde_json::to_vec(&all[(round + 1) % all.len()]).unwrap();
            let cut = line.iter().position(|&b| b >= 0x80).unwrap() + round % 2;
            line.truncate(cut);
            let mut f = OpenOptions::new().append(true).open(&path).unwrap();
            f.write_all(&line).unwrap();
            drop(f);
            assert_eq!(Journal::read(&path).unwrap(), kept, "round {round}");
        }
    }

    #[test]
    fn a_last_entry_without_its_newline_is_not_counted() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("j");
        let [a, b] = [&entries(2)[0], &entries(2)[1]];
        let mut bytes = serde_json::to_vec(a).unwrap();
        bytes.push(b'\n');
        bytes.extend(serde_json::to_vec(b).unwrap());
        std::fs::write(&path, &bytes).unwrap();
        assert_eq!(Journal::read(&path).unwrap(), vec![a.clone()]);
        Journal::open(&path).unwrap().append(b).unwrap();
        assert_eq!(Journal::read(&path).unwrap(), vec![a.clone(), b.clone()]);
    }

    #[test]
    fn a_bad_line_before_the_end_names_its_line() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("j");
        std::fs::write(
            &path,
            "{\"event\":\"learned\",\"demo\":1}\n{oops\n{\"event\":\"learned\",\"demo\":2}\n",
        )
        .unwrap();
        let e = Journal::read(&path).unwrap_err();
        assert!(matches!(e, JournalError::Entry { line: 2, .. }), "{e}");
        assert_eq!(e.to_string(), format!("journal {}:2", path.display()));
    }
}
