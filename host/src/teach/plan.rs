//! Where a session starts: afresh, or where the journal of an interrupted one stopped, with what it
//! recorded of the demo it was on (replayed instead of asked again).

use std::collections::VecDeque;
use std::path::{Path, PathBuf};

use super::journal::{Entry, Journal};
use super::SessionError;
use crate::data::Demo;
use crate::learner::{ConceptId, Memory};
use crate::motor::MotorProgram;

/// The `data` a live session's journal names.
pub const LIVE: &str = "live";

/// The memory a live demo is learned on top of, kept so that the demo can be taken back.
pub fn undo_path(memory: &Path) -> PathBuf {
    let mut p = memory.as_os_str().to_owned();
    p.push(".undo");
    PathBuf::from(p)
}

/// Where a session starts and what it replays.
pub(super) struct Plan {
    pub start_seen: u64,
    pub next: usize,
    pub replay: VecDeque<Entry>,
    pub interrupted: Option<Demo>,
    pub undoable: Option<usize>,
    /// A live session's last finished demo: learned (with its concept) or undone, for the recording.
    pub last: Option<Last>,
}

impl Plan {
    pub fn fresh(mem: &Memory) -> Self {
        Plan {
            start_seen: mem.demos_seen,
            next: 0,
            replay: VecDeque::new(),
            interrupted: None,
            undoable: None,
            last: None,
        }
    }
}

pub(super) enum Last {
    Learned(Demo, ConceptId),
    Undone(Demo),
}

/// The last `Session` entry of a journal and what follows it.
fn last_session(entries: &[Entry], path: &Path) -> Result<usize, SessionError> {
    entries
        .iter()
        .rposition(|e| matches!(e, Entry::Session { .. }))
        .ok_or_else(|| SessionError::Resume(format!("{} records no session", path.display())))
}

fn read_journal(path: &Path) -> Result<Vec<Entry>, SessionError> {
    if !path.exists() {
        return Err(SessionError::Resume(format!(
            "no journal at {}",
            path.display()
        )));
    }
    Ok(Journal::read(path)?)
}

/// A file session's start: the demo the memory stopped before, and what its journal recorded of it.
pub(super) fn plan_file(
    mem: &Memory,
    journal_path: &Path,
    data: &str,
    n: usize,
    resume: bool,
) -> Result<Plan, SessionError> {
    if !resume {
        return Ok(Plan::fresh(mem));
    }
    let entries = read_journal(journal_path)?;
    let start = last_session(&entries, journal_path)?;
    let Entry::Session {
        data: d,
        demos,
        start_seen,
    } = &entries[start]
    else {
        unreachable!("matched above")
    };
    if *demos != n || d != data {
        return Err(SessionError::Resume(format!(
            "the journal's session taught {demos} demos of {d}, not {n} of {data}"
        )));
    }
    let done = mem
        .demos_seen
        .checked_sub(*start_seen)
        .filter(|&k| k as usize <= n)
        .ok_or_else(|| {
            SessionError::Resume(format!(
                "the memory has seen {} demos, the session began at {start_seen}",
                mem.demos_seen
            ))
        })? as usize;
    let replay = entries[start + 1..]
        .iter()
        .filter(|e| match e {
            Entry::Scores { demo, .. }
            | Entry::Unknown { demo, .. }
            | Entry::Judgment { demo, .. }
            | Entry::Name { demo, .. } => *demo == done,
            _ => false,
        })
        .cloned()
        .collect();
    Ok(Plan {
        start_seen: *start_seen,
        next: done,
        replay,
        interrupted: None,
        undoable: None,
        last: None,
    })
}

/// A live session's start: the journal's demos, which were learned and which undone; the memory goes back
/// to before an undone demo when the kill came between the undo's entry and the memory's restoring.
pub(super) fn plan_live(
    mem: &mut Memory,
    memory_path: &Path,
    journal_path: &Path,
) -> Result<Plan, SessionError> {
    let entries = read_journal(journal_path)?;
    let start = last_session(&entries, journal_path)?;
    let (data, start_seen) = match &entries[start] {
        Entry::Session {
            data, start_seen, ..
        } => (data, *start_seen),
        _ => unreachable!("matched above"),
    };
    if data != LIVE {
        return Err(SessionError::Resume(format!(
            "the journal's last session taught {data}, not a live one"
        )));
    }
    let after = &entries[start + 1..];
    let mut shown: Vec<Demo> = Vec::new();
    let mut learned = 0u64;
    let mut undone = 0u64;
    // The last demo event: Learned or Undone, with its index.
    let mut last_event: Option<(usize, bool)> = None;
    for e in after {
        match e {
            Entry::Shown { demo, shown: d } if *demo == shown.len() => shown.push(d.clone()),
            Entry::Shown { demo, .. } => {
                return Err(SessionError::Resume(format!(
                    "the journal shows demo {demo} after {} demos",
                    shown.len()
                )))
            }
            Entry::Learned { demo } => {
                learned += 1;
                last_event = Some((*demo, true));
            }
            Entry::Undone { demo } => {
                undone += 1;
                last_event = Some((*demo, false));
            }
            _ => {}
        }
    }
    let expected = start_seen + learned - undone;
    if let Some((k, false)) = last_event {
        if mem.demos_seen == expected + 1 {
            // Killed after journaling the undo, before the memory went back.
            let before = Memory::load(&undo_path(memory_path))?;
            if before.demos_seen != expected {
                return Err(SessionError::Resume(format!(
                    "demo {k} was undone, but {} holds a memory of {} demos, not {expected}",
                    undo_path(memory_path).display(),
                    before.demos_seen
                )));
            }
            before.save(memory_path)?;
            *mem = before;
        }
    }
    if mem.demos_seen != expected {
        return Err(SessionError::Resume(format!(
            "the memory has seen {} demos, its journal's live session makes {expected}",
            mem.demos_seen
        )));
    }
    let next = shown.len();
    let is_learned = |k: usize| {
        after
            .iter()
            .any(|e| matches!(e, Entry::Learned { demo } if *demo == k))
    };
    // The last shown demo, when it was not learned yet, is taught again under its own index.
    let (next, interrupted) = match shown.last() {
        Some(d) if !is_learned(next - 1) => (next - 1, Some(d.clone())),
        _ => (next, None),
    };
    let replay: VecDeque<Entry> = match interrupted {
        Some(_) => after
            .iter()
            .filter(|e| match e {
                Entry::Shown { demo, .. }
                | Entry::Scores { demo, .. }
                | Entry::Unknown { demo, .. }
                | Entry::Judgment { demo, .. }
                | Entry::Name { demo, .. } => *demo == next,
                _ => false,
            })
            .cloned()
            .collect(),
        None => VecDeque::new(),
    };
    let undo_holds = |k| {
        Memory::load(&undo_path(memory_path))
            .is_ok_and(|m| m.demos_seen + 1 == mem.demos_seen)
            .then_some(k)
    };
    let (undoable, last) = match last_event {
        Some((k, true)) => (
            undo_holds(k),
            learned_concept(after, k).map(|c| Last::Learned(shown[k].clone(), c)),
        ),
        Some((k, false)) => (None, Some(Last::Undone(shown[k].clone()))),
        None => (None, None),
    };
    Ok(Plan {
        start_seen,
        next,
        replay,
        // An interrupted demo is taught first, and takes the undo's place.
        undoable: undoable.filter(|_| interrupted.is_none()),
        interrupted,
        last,
    })
}

/// The concept demo `k` was learned into: the one rewarded, else the one named for it.
fn learned_concept(entries: &[Entry], k: usize) -> Option<ConceptId> {
    entries.iter().rev().find_map(|e| match e {
        Entry::Judgment {
            demo,
            concept,
            reward: true,
        } if *demo == k => Some(*concept),
        Entry::Name { demo, concept, .. } if *demo == k => Some(*concept),
        _ => None,
    })
}

/// The motor programs the journal's last session made, but for those of demos it undid.
pub(super) fn journaled_programs(journal_path: &Path) -> Result<Vec<MotorProgram>, SessionError> {
    let entries = Journal::read(journal_path)?;
    let start = entries
        .iter()
        .rposition(|e| matches!(e, Entry::Session { .. }))
        .unwrap_or(0);
    let after = &entries[start..];
    // An undone demo's index is never shown again, so its programs are the ones made before its undo.
    let undone: Vec<usize> = after
        .iter()
        .filter_map(|e| match e {
            Entry::Undone { demo } => Some(*demo),
            _ => None,
        })
        .collect();
    Ok(after
        .iter()
        .filter_map(|e| match e {
            Entry::Motor { demo, program } if !undone.contains(demo) => Some((**program).clone()),
            _ => None,
        })
        .collect())
}

/// Gives every concept of `memory` without a motor program the one `programs` holds for it (concept ids
/// are the same on replay: the learner replays the journaled scores and judgments exactly).
pub(super) fn restore_programs(memory: &mut Memory, programs: &[MotorProgram]) {
    for p in programs {
        if memory.concept(p.concept).is_some() && memory.motor.program(p.concept).is_none() {
            memory.motor.set(p.clone());
        }
    }
}
