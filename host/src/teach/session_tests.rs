//! A live session against the file session: the same demos make the same memory; an undo, a kill and a
//! resume agree with a session that had none. The robot here scores with the host's own HMMs (the device's
//! agreement with them is hil-sim's test); the teacher is the oracle.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};

use super::*;
use crate::data;
use crate::hmm::{GaussianHmm, Sequence};
use crate::learner::{ConceptId, Judgment, ModelId, OracleTeacher};
use crate::progress::Quiet;

/// Scores with the models of the memory it was last synced with.
#[derive(Default)]
struct HostRobot {
    models: Vec<(ModelId, GaussianHmm)>,
}

impl Robot for HostRobot {
    fn score(&mut self, x: &Sequence) -> Result<Vec<(ModelId, f64)>, RobotError> {
        Ok(self
            .models
            .iter()
            .map(|(id, h)| (*id, h.log_likelihood(x)))
            .collect())
    }
    fn perform(&mut self, _: ConceptId) -> Result<bool, RobotError> {
        Ok(false)
    }
    fn sync(&mut self, memory: &Memory) -> Result<(), RobotError> {
        self.models = memory
            .models
            .iter()
            .map(|m| (m.id, m.hmm.clone()))
            .collect();
        Ok(())
    }
}

/// The oracle, who panics (a kill) at its `kill_at`-th judgment.
struct Oracle {
    inner: OracleTeacher,
    judged: usize,
    kill_at: Option<usize>,
}

impl Oracle {
    fn new(kill_at: Option<usize>) -> Self {
        Oracle {
            inner: OracleTeacher::new(),
            judged: 0,
            kill_at,
        }
    }
    fn knowing(memory: &Memory) -> Self {
        let mut o = Oracle::new(None);
        for c in &memory.concepts {
            o.inner.remember(c.id, &c.name);
        }
        o
    }
}

impl Teacher for Oracle {
    fn judge(&mut self, concept: ConceptId) -> Judgment {
        self.judged += 1;
        if Some(self.judged) == self.kill_at {
            panic!("killed");
        }
        self.inner.judge(concept)
    }
    fn name_new_concept(&mut self, concept: ConceptId) -> String {
        self.inner.name_new_concept(concept)
    }
    fn is_new_concept(&mut self) -> bool {
        self.inner.is_new_concept()
    }
    fn shown(&mut self, demo: &Demo) {
        self.inner.shown(demo)
    }
    fn named(&mut self, concept: ConceptId, name: &str) {
        self.inner.named(concept, name)
    }
}

/// Nine demos of three concepts, in an order that punishes, rewards and makes concepts.
fn demos() -> Vec<Demo> {
    demos_of(["circle", "rectangle", "chevron"])
}

/// Three rounds of a demo of each of `pick`, in that order.
fn demos_of(pick: [&str; 3]) -> Vec<Demo> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/dollar1/relational.jsonl");
    let all = data::load(&path).unwrap();
    let mut out: Vec<Demo> = Vec::new();
    for round in 0..3 {
        for c in pick {
            out.push(
                all.iter()
                    .filter(|d| d.concept == c)
                    .nth(round)
                    .unwrap()
                    .clone(),
            );
        }
    }
    out
}

fn config(memory: &Path, start: Start) -> TeachConfig {
    TeachConfig {
        data_name: "demos".into(),
        memory_path: memory.into(),
        start,
        verbose: false,
    }
}

fn fresh() -> Memory {
    Memory::new(LearnerConfig::default(), 7)
}

/// Teaches `demos` live from `memory` (a fresh one unless it exists), the oracle knowing its concepts.
fn live(
    path: &Path,
    start: Start,
    demos: &[Demo],
    kill_at: Option<usize>,
    record: Option<&Path>,
) -> Result<Memory, SessionError> {
    let memory = open_memory(path, &LearnerConfig::default(), 7)?;
    let mut teacher = Oracle::knowing(&memory);
    teacher.kill_at = kill_at;
    let mut robot = HostRobot::default();
    let recording = record.map(|p| Recording::open(p).unwrap());
    let mut s = Session::open(
        &config(path, start),
        Source::Live,
        memory,
        &mut robot,
        recording,
    )?;
    if let Some(d) = s.take_interrupted() {
        s.learn(&d, None, &mut teacher)?;
    }
    for d in demos {
        s.learn(d, None, &mut teacher)?;
    }
    Ok(s.memory().clone())
}

fn from_file(dir: &Path, demos: &[Demo]) -> Memory {
    let path = dir.join("file.json");
    let mut robot = HostRobot::default();
    let mut teacher = Oracle::new(None);
    let cfg = TeachConfig {
        data_name: "d".into(),
        ..config(&path, Start::Fresh)
    };
    teach(&cfg, demos, fresh(), &mut robot, &mut teacher, &Quiet).unwrap();
    Memory::load(&path).unwrap()
}

#[test]
fn a_live_session_and_teach_of_its_recording_make_the_same_memory() {
    let dir = tempfile::tempdir().unwrap();
    let (memory, record) = (dir.path().join("m.json"), dir.path().join("r.jsonl"));
    let demos = demos();
    let learned = live(&memory, Start::Fresh, &demos, None, Some(&record)).unwrap();
    assert_eq!(learned, Memory::load(&memory).unwrap(), "saved");
    assert_eq!(learned.demos_seen, demos.len() as u64);
    let recorded = data::load(&record).unwrap();
    let ids: Vec<&str> = recorded.iter().map(|d| d.id.as_str()).collect();
    assert_eq!(ids, demos.iter().map(|d| d.id.as_str()).collect::<Vec<_>>());
    // The recording holds what the person's answers made of each demo: here, the oracle's meanings.
    for (r, d) in recorded.iter().zip(&demos) {
        assert_eq!((&r.points, &r.concept), (&d.points, &d.concept));
    }
    assert_eq!(from_file(dir.path(), &recorded), learned);
}

#[test]
fn an_undo_takes_the_memory_and_the_recording_back_and_a_resume_agrees() {
    let dir = tempfile::tempdir().unwrap();
    let (memory, record) = (dir.path().join("m.json"), dir.path().join("r.jsonl"));
    let demos = demos();
    let path = memory.as_path();
    let before = {
        let mem = fresh();
        let mut robot = HostRobot::default();
        let mut teacher = Oracle::new(None);
        let rec = Recording::open(&record).unwrap();
        let mut s = Session::open(
            &config(path, Start::Fresh),
            Source::Live,
            mem,
            &mut robot,
            Some(rec),
        )
        .unwrap();
        assert!(!s.can_undo());
        for d in &demos[..4] {
            s.learn(d, None, &mut teacher).unwrap();
        }
        let before = s.memory().clone();
        // A mistaken demo (a rectangle said to mean "circle") taught, then taken back.
        let mut wrong = demos[4].clone();
        wrong.id = "mistake".into();
        wrong.concept = "circle".into();
        s.learn(&wrong, None, &mut teacher).unwrap();
        assert!(s.can_undo());
        assert_eq!(data::load(&record).unwrap().len(), 5);
        assert_eq!(s.undo().unwrap(), Some(4));
        assert!(!s.can_undo(), "one step back only");
        assert_eq!(s.undo().unwrap(), None);
        assert_eq!(s.memory(), &before);
        assert_eq!(Memory::load(path).unwrap(), before);
        assert_eq!(data::load(&record).unwrap().len(), 4);
        before
    };
    // A resumed session goes on from there, and ends where a session without the mistake ends.
    let after = live(path, Start::Resume, &demos[4..], None, Some(&record)).unwrap();
    assert_ne!(after, before);
    assert_eq!(from_file(dir.path(), &demos), after);
    assert_eq!(data::load(&record).unwrap().len(), demos.len());
}

#[test]
fn a_kill_between_an_undo_and_the_memory_going_back_is_finished_by_the_resume() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.json");
    let demos = demos();
    live(&path, Start::Fresh, &demos[..3], None, None).unwrap();
    let after_two = {
        let d2 = dir.path().join("two.json");
        live(&d2, Start::Fresh, &demos[..2], None, None).unwrap()
    };
    // The undo's entry is journaled; the memory file still holds three demos.
    let mut j = Journal::open(&Journal::path_for(&path)).unwrap();
    j.append(&Entry::Undone { demo: 2 }).unwrap();
    drop(j);
    let memory = Memory::load(&path).unwrap();
    let mut robot = HostRobot::default();
    let s = Session::open(
        &config(&path, Start::Resume),
        Source::Live,
        memory,
        &mut robot,
        None,
    )
    .unwrap();
    assert_eq!(s.memory(), &after_two);
    assert_eq!(Memory::load(&path).unwrap(), after_two);
    assert_eq!(s.next_index(), 3, "an undone index is never shown again");
}

#[test]
fn a_live_session_killed_mid_judgment_resumes_the_demo_it_was_on() {
    let whole = {
        let dir = tempfile::tempdir().unwrap();
        live(
            &dir.path().join("m.json"),
            Start::Fresh,
            &demos(),
            None,
            None,
        )
        .unwrap()
    };
    for kill_at in [2, 5, 9] {
        let dir = tempfile::tempdir().unwrap();
        let (path, record): (PathBuf, PathBuf) = (dir.path().join("m.json"), dir.path().join("r"));
        let demos = demos();
        let killed = catch_unwind(AssertUnwindSafe(|| {
            live(&path, Start::Fresh, &demos, Some(kill_at), Some(&record))
        }));
        assert!(killed.is_err(), "killed at judgment {kill_at}");
        let done = Memory::load(&path).map_or(0, |m| m.demos_seen as usize);
        let resumed = live(
            &path,
            Start::Resume,
            &demos[done + 1..],
            None,
            Some(&record),
        )
        .unwrap();
        assert_eq!(resumed, whole, "killed at judgment {kill_at}");
        let ids: Vec<String> = data::load(&record)
            .unwrap()
            .into_iter()
            .map(|d| d.id)
            .collect();
        assert_eq!(ids, demos.iter().map(|d| d.id.clone()).collect::<Vec<_>>());
    }
}

#[test]
fn a_resume_puts_a_learned_demo_the_kill_kept_from_the_recording_back_in() {
    let dir = tempfile::tempdir().unwrap();
    let (path, record) = (dir.path().join("m.json"), dir.path().join("r.jsonl"));
    let demos = demos();
    live(&path, Start::Fresh, &demos[..3], None, Some(&record)).unwrap();
    // The kill came after `learned` was journaled, before the line was appended.
    let mut kept = data::load(&record).unwrap();
    let last = kept.pop().unwrap();
    data::jsonl::save(&record, &kept).unwrap();
    live(&path, Start::Resume, &[], None, Some(&record)).unwrap();
    kept.push(last);
    assert_eq!(data::load(&record).unwrap(), kept);
}

/// The oracle that panics (a kill) when asked its `kill_at_name`-th name, and, when `asks_nothing`, as
/// soon as it is asked whether a demo is new (a resume must replay that answer).
struct NamingKilled {
    inner: Oracle,
    named: usize,
    kill_at_name: Option<usize>,
    asks_nothing: bool,
    /// Answers "is it new?" always so, when set.
    says: Option<bool>,
}

impl Teacher for NamingKilled {
    fn judge(&mut self, concept: ConceptId) -> Judgment {
        self.inner.judge(concept)
    }
    fn name_new_concept(&mut self, concept: ConceptId) -> String {
        self.named += 1;
        if Some(self.named) == self.kill_at_name {
            panic!("killed");
        }
        self.inner.name_new_concept(concept)
    }
    fn is_new_concept(&mut self) -> bool {
        assert!(!self.asks_nothing, "the journaled answer is replayed");
        let new = self.inner.inner.is_new_concept();
        self.says.unwrap_or(new)
    }
    fn shown(&mut self, demo: &Demo) {
        self.inner.shown(demo)
    }
    fn named(&mut self, concept: ConceptId, name: &str) {
        self.inner.named(concept, name)
    }
}

/// A rejecting memory's live session at `path` (made when missing), taught `demos` after the interrupted
/// one; returns the memory.
fn live_rejecting(path: &Path, start: Start, demos: &[Demo], teacher: &mut NamingKilled) -> Memory {
    let memory = if path.exists() {
        Memory::load(path).unwrap()
    } else {
        let mut m = fresh();
        m.reject = Some(Default::default());
        m
    };
    let mut robot = HostRobot::default();
    let mut s =
        Session::open(&config(path, start), Source::Live, memory, &mut robot, None).unwrap();
    if let Some(d) = s.take_interrupted() {
        s.learn(&d, None, teacher).unwrap();
    }
    for d in demos {
        s.learn(d, None, teacher).unwrap();
    }
    s.memory().clone()
}

fn teacher(
    kill_at_name: Option<usize>,
    asks_nothing: bool,
    memory: Option<&Memory>,
) -> NamingKilled {
    NamingKilled {
        inner: memory.map_or_else(|| Oracle::new(None), Oracle::knowing),
        named: 0,
        kill_at_name,
        asks_nothing,
        says: None,
    }
}

#[test]
fn a_rejecting_session_asks_if_a_rejected_demo_is_new_and_a_resume_replays_the_answer() {
    // A lone circle exemplar explains a rectangle or a chevron well enough; these two explain no circle.
    let demos = demos_of(["chevron", "rectangle", "circle"]);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.json");
    let whole = live_rejecting(&path, Start::Fresh, &demos, &mut teacher(None, false, None));
    let entries = Journal::read(&Journal::path_for(&path)).unwrap();
    let asked: Vec<(usize, bool)> = entries.iter().filter_map(Entry::unknown).collect();
    let punished = |k: usize| {
        entries
            .iter()
            .filter(|e| matches!(e, Entry::Judgment { demo, reward: false, .. } if *demo == k))
            .count()
    };
    // The second and third concepts' first demos are rejected: asked, said new, made with no punishment.
    assert!(
        asked.contains(&(1, true)) && asked.contains(&(2, true)),
        "{asked:?}"
    );
    assert_eq!((punished(1), punished(2)), (0, 0));
    assert_eq!(whole.concepts.len(), 3);
    // A demo of a known concept answered "not new" is guessed and rewarded as without rejection.
    for &(k, new) in &asked {
        let rewarded = entries
            .iter()
            .any(|e| matches!(e, Entry::Judgment { demo, reward: true, .. } if *demo == k));
        assert_eq!(rewarded, !new, "demo {k}");
    }

    // Killed while naming the third concept (after its "new" was journaled): the resume replays the
    // answer without asking again, and ends with the same memory.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.json");
    let killed = catch_unwind(AssertUnwindSafe(|| {
        live_rejecting(
            &path,
            Start::Fresh,
            &demos,
            &mut teacher(Some(3), false, None),
        )
    }));
    assert!(killed.is_err());
    let before = Memory::load(&path).unwrap();
    assert_eq!(before.demos_seen, 2);
    live_rejecting(
        &path,
        Start::Resume,
        &[],
        &mut teacher(None, true, Some(&before)),
    );
    let resumed = Memory::load(&path).unwrap();
    let after = live_rejecting(
        &path,
        Start::Resume,
        &demos[3..],
        &mut teacher(None, false, Some(&resumed)),
    );
    assert_eq!(after, whole);

    // A teacher who says "not new" every time: the search guesses as without rejection, to the same memory.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.json");
    let mut no = teacher(None, false, None);
    no.says = Some(false);
    let searched = live_rejecting(&path, Start::Fresh, &demos, &mut no);
    let plain = live(
        &dir.path().join("plain.json"),
        Start::Fresh,
        &demos,
        None,
        None,
    )
    .unwrap();
    assert_eq!(
        (searched.models, searched.concepts),
        (plain.models, plain.concepts)
    );
}
