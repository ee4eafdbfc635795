//! One teach session, a demonstration at a time, whatever the front end: [`super::teach`] feeds it the
//! demos of a file, the web page the strokes a person draws. Every step is journaled before it is acted
//! on, so that a killed session resumes where it was (see [`super::journal`]).
//!
//! A live session journals each demonstration itself ([`Entry::Shown`]), since no file holds it, and can
//! take back the last one ([`Session::undo`]): the memory before each live demo is kept beside the memory
//! file (`MEMORY.undo`), and an undo is journaled ([`Entry::Undone`]) before the memory goes back.

use std::collections::VecDeque;
use std::path::PathBuf;

use super::journal::{Entry, Journal};
use super::plan::{journaled_programs, plan_file, plan_live, restore_programs, Last, Plan};
pub use super::plan::{undo_path, LIVE};
use super::record::Recording;
use super::{Robot, SessionError, SessionSummary, Start, TeachConfig};
use crate::data::{Demo, FeatureConfig};
use crate::learner::{ConceptId, Judgment, Learner, Memory, ModelId, Outcome, Teacher};
use crate::motor::MotorProgram;

/// Where a session's demonstrations come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Source<'a> {
    /// A data file: `demos` demonstrations, taught in order; a resume must name the same file.
    File {
        /// The file's name as the journal records it.
        name: &'a str,
        /// How many demos it holds.
        demos: usize,
    },
    /// Demonstrations made as the session goes (a person drawing); journaled as they come.
    Live,
}

/// A teach session in progress.
pub struct Session<'r> {
    memory_path: PathBuf,
    memory: Memory,
    journal: Journal,
    robot: &'r mut dyn Robot,
    /// Programs babbled in this session (also those of an interrupted run its saved memory lacks).
    babbled: Vec<MotorProgram>,
    live: bool,
    verbose: bool,
    next: usize,
    replay: VecDeque<Entry>,
    interrupted: Option<Demo>,
    undoable: Option<usize>,
    recording: Option<Recording>,
    summary: SessionSummary,
}

impl<'r> Session<'r> {
    /// Opens a session on `memory` (see [`super::open_memory`]): plans the start (afresh, or where the
    /// journal of an interrupted one stopped), journals the start of a fresh session and brings the robot's
    /// tables in step. A live session may append what it learns to `recording`.
    pub fn open(
        cfg: &TeachConfig,
        source: Source<'_>,
        mut memory: Memory,
        robot: &'r mut dyn Robot,
        recording: Option<Recording>,
    ) -> Result<Self, SessionError> {
        let resume = cfg.start == Start::Resume;
        let journal_path = Journal::path_for(&cfg.memory_path);
        let live = source == Source::Live;
        let mut plan = match source {
            Source::File { name, demos } => plan_file(&memory, &journal_path, name, demos, resume)?,
            Source::Live if resume => plan_live(&mut memory, &cfg.memory_path, &journal_path)?,
            Source::Live => Plan::fresh(&memory),
        };
        let mut journal = Journal::open(&journal_path)?;
        if !resume {
            journal.append(&Entry::Session {
                data: match source {
                    Source::File { name, .. } => name.to_string(),
                    Source::Live => LIVE.to_string(),
                },
                demos: match source {
                    Source::File { demos, .. } => demos,
                    Source::Live => 0,
                },
                start_seen: plan.start_seen,
            })?;
        }
        // Programs babbled in the interrupted run that its last saved memory does not hold yet.
        let babbled = if resume {
            journaled_programs(&journal_path)?
        } else {
            Vec::new()
        };
        restore_programs(&mut memory, &babbled);
        let mut recording = recording;
        if let (Some(r), Some(last)) = (recording.as_mut(), plan.last.take()) {
            reconcile(r, &memory, last)?;
        }
        robot.sync(&memory)?;
        Ok(Session {
            memory_path: cfg.memory_path.clone(),
            memory,
            journal,
            robot,
            babbled,
            live,
            verbose: cfg.verbose,
            summary: SessionSummary {
                first_demo: plan.next,
                ..SessionSummary::default()
            },
            next: plan.next,
            replay: plan.replay,
            interrupted: plan.interrupted,
            undoable: plan.undoable,
            recording,
        })
    }

    /// The index of the next demonstration (of the file, or of the live session's journal).
    pub fn next_index(&self) -> usize {
        self.next
    }

    /// What the learner knows now.
    pub fn memory(&self) -> &Memory {
        &self.memory
    }

    /// The robot, e.g. to stream a live stroke's frames to it while it is drawn.
    pub fn robot(&mut self) -> &mut dyn Robot {
        &mut *self.robot
    }

    /// How demos become the learner's features: the memory's own perception.
    pub fn features(&self) -> &FeatureConfig {
        &self.memory.features
    }

    /// A resumed live session's demonstration that was being taught when the session stopped: teach it
    /// (with [`Session::learn`]) before any new one; the judgments already journaled are replayed.
    pub fn take_interrupted(&mut self) -> Option<Demo> {
        self.interrupted.take()
    }

    /// Whether the last demonstration can be taken back (live sessions, once per demo).
    pub fn can_undo(&self) -> bool {
        self.undoable.is_some()
    }

    /// Teaches one demonstration: the robot scores it (unless `scores` holds what it reported while the
    /// demo was streamed to it, or the journal already holds them), the learner searches with that ranking,
    /// the robot performs each guess and `teacher` judges (Figure 3); the memory is saved, journaled and
    /// synced to the robot. Returns what the learner did.
    pub fn learn(
        &mut self,
        demo: &Demo,
        scores: Option<Vec<(ModelId, f64)>>,
        teacher: &mut dyn Teacher,
    ) -> Result<Outcome, SessionError> {
        let i = self.next;
        if self.live {
            self.begin_live(i, demo)?;
        }
        teacher.shown(demo);
        let x = self.memory.features.extract(demo);
        let scores = match self.replay.front() {
            Some(Entry::Scores { demo, scores, .. }) if *demo == i => {
                let s = scores.clone();
                self.replay.pop_front();
                s
            }
            _ => {
                self.replay.clear();
                let s = match scores {
                    _ if self.memory.models.is_empty() => Vec::new(),
                    Some(s) => s,
                    None => self.robot.score(&x)?,
                };
                self.journal.append(&Entry::Scores {
                    demo: i,
                    id: demo.id.clone(),
                    scores: s.clone(),
                })?;
                s
            }
        };
        let mut learner = Learner {
            memory: std::mem::replace(&mut self.memory, Memory::new(Default::default(), 0)),
        };
        let names_of = learner
            .memory
            .concepts
            .iter()
            .map(|c| (c.id, c.name.clone()))
            .collect::<std::collections::HashMap<_, _>>();
        let names = move |c: ConceptId| {
            names_of
                .get(&c)
                .cloned()
                .unwrap_or_else(|| format!("concept {c}"))
        };
        let mut st = SessionTeacher {
            robot: &mut *self.robot,
            teacher,
            journal: &mut self.journal,
            demo: i,
            replay: std::mem::take(&mut self.replay),
            names: &names,
            verbose: self.verbose,
            asked: None,
            error: None,
        };
        let result = learner.observe_scored(&x, &scores, &mut st);
        let error = st.error.take();
        let asked = st.asked;
        // The memory comes back whatever happened: a failed step is not saved, so it is not learned.
        self.memory = learner.memory;
        let outcome = result.map_err(|source| SessionError::Learn {
            id: demo.id.clone(),
            source,
        })?;
        if let Some(e) = error {
            return Err(e);
        }
        let memory = &mut self.memory;
        restore_programs(memory, &self.babbled);
        let mut made = Vec::new();
        let journal = &mut self.journal;
        let mut journal_error = None;
        self.robot.babble_new(memory, &mut |program| {
            let entry = Entry::Motor {
                demo: i,
                program: Box::new(program.clone()),
            };
            if let Err(e) = journal.append(&entry) {
                journal_error.get_or_insert(e);
            }
            made.push(program.clone());
        })?;
        if let Some(e) = journal_error {
            return Err(e.into());
        }
        self.babbled.extend(made);
        self.memory.save(&self.memory_path)?;
        self.journal.append(&Entry::Learned { demo: i })?;
        if let Some(r) = self.recording.as_mut() {
            r.append(&recorded(demo, &self.memory, outcome.concept))?;
        }
        self.summary
            .first_reinforcement
            .push(outcome.first_reinforcement);
        self.summary.punishments.push(outcome.punishments);
        self.summary.asked_new.push(asked);
        self.summary.learned += 1;
        self.next = i + 1;
        self.undoable = self.live.then_some(i);
        self.robot.sync(&self.memory)?;
        Ok(outcome)
    }

    /// A live demo is journaled (unless it is the interrupted one, already journaled) and the memory it is
    /// learned on is kept for an undo.
    fn begin_live(&mut self, i: usize, demo: &Demo) -> Result<(), SessionError> {
        self.undoable = None;
        let journaled = self
            .replay
            .iter()
            .any(|e| matches!(e, Entry::Shown { demo: d, .. } if *d == i));
        if journaled {
            self.replay
                .retain(|e| !matches!(e, Entry::Shown { demo: d, .. } if *d == i));
        } else {
            self.journal.append(&Entry::Shown {
                demo: i,
                shown: demo.clone(),
            })?;
        }
        self.memory.save(&undo_path(&self.memory_path))?;
        Ok(())
    }

    /// Takes back the last live demonstration: journals the undo, puts the memory (and the robot's tables)
    /// back to what they were before it, and removes it from the recording. `Ok(None)` when there is
    /// nothing to take back; else the demo's index.
    pub fn undo(&mut self) -> Result<Option<usize>, SessionError> {
        let Some(k) = self.undoable else {
            return Ok(None);
        };
        let before = Memory::load(&undo_path(&self.memory_path))?;
        let id = self.recording_id_of(k)?;
        self.journal.append(&Entry::Undone { demo: k })?;
        before.save(&self.memory_path)?;
        self.memory = before;
        if let (Some(r), Some(id)) = (self.recording.as_mut(), id) {
            r.remove_last(&id)?;
        }
        // Programs babbled for the undone demo's concepts must not go to the concept that takes their id.
        self.babbled = journaled_programs(&Journal::path_for(&self.memory_path))?;
        self.undoable = None;
        self.summary.learned -= 1;
        self.summary.first_reinforcement.pop();
        self.summary.punishments.pop();
        self.summary.asked_new.pop();
        self.robot.sync(&self.memory)?;
        Ok(Some(k))
    }

    fn recording_id_of(&self, k: usize) -> Result<Option<String>, SessionError> {
        if self.recording.is_none() {
            return Ok(None);
        }
        let entries = Journal::read(&Journal::path_for(&self.memory_path))?;
        Ok(entries.iter().rev().find_map(|e| match e {
            Entry::Shown { demo, shown } if *demo == k => Some(shown.id.clone()),
            _ => None,
        }))
    }

    /// The session's summary, ending it.
    pub fn finish(self) -> SessionSummary {
        let mut s = self.summary;
        s.concepts = self.memory.concepts.len();
        s.wm = self.memory.wm_size();
        s.ltm = self.memory.ltm_size();
        s
    }
}

/// A learned demo as the recording keeps it: `label` and `concept` are the name of the concept it was
/// learned into (what the person's answers made of it).
fn recorded(demo: &Demo, memory: &Memory, concept: ConceptId) -> Demo {
    let name = memory
        .concept(concept)
        .map_or_else(|| format!("concept-{concept}"), |c| c.name.clone());
    Demo {
        label: name.clone(),
        concept: name,
        ..demo.clone()
    }
}

/// Brings the recording in step with the journal after a kill: the last learned demo is in it, an undone
/// one is not.
fn reconcile(r: &mut Recording, memory: &Memory, last: Last) -> Result<(), SessionError> {
    match last {
        Last::Learned(demo, concept) => {
            if r.last_id()?.as_deref() != Some(demo.id.as_str()) {
                r.append(&recorded(&demo, memory, concept))?;
            }
        }
        Last::Undone(demo) => r.remove_last(&demo.id)?,
    }
    Ok(())
}

/// Between the learner and the teacher: the robot performs each guess before the teacher judges it, and
/// every judgment and name is journaled first. Judgments already journaled (a resumed demo) are replayed.
struct SessionTeacher<'a> {
    robot: &'a mut dyn Robot,
    teacher: &'a mut dyn Teacher,
    journal: &'a mut Journal,
    demo: usize,
    replay: VecDeque<Entry>,
    names: &'a dyn Fn(ConceptId) -> String,
    verbose: bool,
    /// The answer to "is this a new concept?", when the robot rejected the demo and asked.
    asked: Option<bool>,
    error: Option<SessionError>,
}

impl Teacher for SessionTeacher<'_> {
    fn judge(&mut self, concept: ConceptId) -> Judgment {
        if let Some(Entry::Judgment {
            concept: c, reward, ..
        }) = self.replay.front()
        {
            if *c == concept {
                let r = *reward;
                self.replay.pop_front();
                return if r {
                    Judgment::Reward
                } else {
                    Judgment::Punish
                };
            }
        }
        self.replay.clear();
        match self.robot.perform(concept) {
            Ok(_) if !self.verbose => {}
            Ok(true) => eprintln!("  the robot performs {:?}", (self.names)(concept)),
            Ok(false) => eprintln!(
                "  the robot guesses {:?}; it has no motor program for it yet, so nothing was performed",
                (self.names)(concept)
            ),
            Err(e) => eprintln!(
                "  the robot guesses {:?} but could not perform it: {}",
                (self.names)(concept),
                with_causes(&e)
            ),
        }
        let j = self.teacher.judge(concept);
        let entry = Entry::Judgment {
            demo: self.demo,
            concept,
            reward: j == Judgment::Reward,
        };
        if let Err(e) = self.journal.append(&entry) {
            self.error.get_or_insert(e.into());
        }
        j
    }

    fn is_new_concept(&mut self) -> bool {
        match self.replay.front() {
            Some(&Entry::Unknown { new, .. }) => {
                self.replay.pop_front();
                self.asked = Some(new);
                return new;
            }
            // Journaled before the question was asked: the search went on, and its answers replay.
            Some(Entry::Judgment { .. } | Entry::Name { .. }) => return false,
            _ => {}
        }
        self.replay.clear();
        if self.verbose {
            eprintln!("  the robot knows none of its concepts in this demonstration");
        }
        let new = self.teacher.is_new_concept();
        let entry = Entry::Unknown {
            demo: self.demo,
            new,
        };
        if let Err(e) = self.journal.append(&entry) {
            self.error.get_or_insert(e.into());
        }
        self.asked = Some(new);
        new
    }

    fn name_new_concept(&mut self, concept: ConceptId) -> String {
        if let Some(Entry::Name {
            concept: c, name, ..
        }) = self.replay.front()
        {
            if *c == concept {
                let n = name.clone();
                self.replay.pop_front();
                // The teacher gave this name before the interruption: it must know it again.
                self.teacher.named(concept, &n);
                return n;
            }
        }
        let name = self.teacher.name_new_concept(concept);
        if let Err(e) = self.journal.append(&Entry::Name {
            demo: self.demo,
            concept,
            name: name.clone(),
        }) {
            self.error.get_or_insert(e.into());
        }
        name
    }
}

/// An error and its causes on one line (`a: b: c`), as the binary prints them.
fn with_causes(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        s.push_str(": ");
        s.push_str(&c.to_string());
        cause = c.source();
    }
    s
}
