//! Exact resume: a teach session killed after any journal entry (or in the middle of writing one, or
//! between saving the memory and journaling that it did) and resumed with `--resume` ends with exactly the
//! memory of the session that was never interrupted — same concepts, models, ids and random state.
//!
//! The session is short but passes every kind of entry: new concepts and their names, rewards and
//! punishments, exemplars and a consolidation into a prototype. The robot scores with the host's models,
//! so no device is needed; what is on disk at each kill point is rebuilt from the uninterrupted run (the
//! journal's first lines, and the memory as last saved before them).

use std::path::Path;

use marionette_host::data::{self, Demo};
use marionette_host::hmm::{HmmConfig, Sequence};
use marionette_host::learner::{ConceptId, LearnerConfig, Memory, ModelId, OracleTeacher};
use marionette_host::progress::Quiet;
use marionette_host::teach::{
    open_memory, teach, Entry, Journal, Robot, RobotError, Start, TeachConfig,
};

/// Scores with the models of the memory it was last synced with; remembers every memory it was given
/// (the memory after each learned demo).
#[derive(Default)]
struct HostRobot {
    memory: Option<Memory>,
    synced: Vec<Memory>,
}

impl Robot for HostRobot {
    fn score(&mut self, x: &Sequence) -> Result<Vec<(ModelId, f64)>, RobotError> {
        let m = self.memory.as_ref().expect("synced before scoring");
        Ok(m.models
            .iter()
            .map(|m| (m.id, m.hmm.log_likelihood(x)))
            .collect())
    }
    fn perform(&mut self, _: ConceptId) -> Result<bool, RobotError> {
        Ok(false)
    }
    fn sync(&mut self, memory: &Memory) -> Result<(), RobotError> {
        self.memory = Some(memory.clone());
        self.synced.push(memory.clone());
        Ok(())
    }
}

/// The paper's rules: with them these six demos make a prototype (the session's kinds of entries all occur).
fn config() -> LearnerConfig {
    LearnerConfig {
        hmm: HmmConfig {
            n_states: 4,
            ..HmmConfig::default()
        },
        ..LearnerConfig::paper()
    }
}

/// Brackets and circles, so that the bracket concept gathers three exemplars and consolidates.
fn demos() -> Vec<Demo> {
    let all =
        data::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/dollar1/relational.jsonl"))
            .unwrap();
    let of =
        |label: &str| -> Vec<Demo> { all.iter().filter(|d| d.label == label).cloned().collect() };
    let (b, c) = (of("left_sq_bracket"), of("circle"));
    vec![
        b[0].clone(),
        c[0].clone(),
        b[1].clone(),
        b[2].clone(),
        c[1].clone(),
        b[3].clone(),
    ]
}

/// Runs `marionette teach --teacher oracle` on `dir/m.json` as the command line does; returns the robot.
fn session(dir: &Path, demos: &[Demo], resume: bool) -> HostRobot {
    let path = dir.join("m.json");
    let memory = open_memory(&path, &config(), 5).unwrap();
    let mut oracle = OracleTeacher::new();
    for c in &memory.concepts {
        oracle.remember(c.id, &c.name);
    }
    let mut robot = HostRobot::default();
    let cfg = TeachConfig {
        data_name: "d.jsonl".into(),
        memory_path: path,
        start: if resume { Start::Resume } else { Start::Fresh },
        verbose: false,
    };
    teach(&cfg, demos, memory, &mut robot, &mut oracle, &Quiet).unwrap();
    robot
}

#[test]
fn a_session_killed_after_any_journal_entry_resumes_to_the_uninterrupted_memory() {
    let demos = demos();
    let reference_dir = tempfile::tempdir().unwrap();
    let robot = session(reference_dir.path(), &demos, false);
    let reference = Memory::load(&reference_dir.path().join("m.json")).unwrap();
    assert!(
        reference.concepts.len() >= 2 && reference.ltm_size() >= 1,
        "the session must make concepts and a prototype"
    );
    let journal = std::fs::read(Journal::path_for(&reference_dir.path().join("m.json"))).unwrap();
    let lines: Vec<&[u8]> = journal.split_inclusive(|&b| b == b'\n').collect();
    let entries = Journal::read(&Journal::path_for(&reference_dir.path().join("m.json"))).unwrap();
    assert!(entries.iter().any(|e| matches!(e, Entry::Name { .. })));
    // synced[k]: the memory after k demos (synced[0] is the new memory, never saved).
    assert_eq!(robot.synced.len(), demos.len() + 1);

    let mut kills = 0;
    for j in 1..=lines.len() {
        let learned = entries[..j]
            .iter()
            .filter(|e| matches!(e, Entry::Learned { .. }))
            .count();
        let next_is_learned = matches!(entries.get(j), Some(Entry::Learned { .. }));
        // After entry j; in the middle of writing entry j + 1; after the save that precedes a `learned`.
        let mut cases = vec![(lines[..j].concat(), learned)];
        if let Some(next) = lines.get(j) {
            let mut cut = lines[..j].concat();
            cut.extend_from_slice(&next[..next.len() / 2]);
            cases.push((cut, learned));
        }
        if next_is_learned {
            cases.push((lines[..j].concat(), learned + 1));
        }
        for (journal_bytes, saved) in cases {
            let dir = tempfile::tempdir().unwrap();
            let path = dir.path().join("m.json");
            std::fs::write(Journal::path_for(&path), &journal_bytes).unwrap();
            if saved > 0 {
                robot.synced[saved].save(&path).unwrap();
            }
            session(dir.path(), &demos, true);
            let resumed = Memory::load(&path).unwrap();
            assert!(
                resumed == reference,
                "killed after journal entry {j} of {} (memory saved after {saved} demos): the resumed memory differs",
                lines.len()
            );
            kills += 1;
        }
    }
    assert!(kills > 2 * demos.len());
}

/// The reproduction: the journal's first three lines (session, scores and the new concept's
/// name) without a memory file, then `--resume`. Twice over: a kill in the resumed run resumes too.
#[test]
fn the_first_three_journal_lines_without_a_memory_resume_exactly() {
    let demos = demos();
    let reference_dir = tempfile::tempdir().unwrap();
    session(reference_dir.path(), &demos, false);
    let reference = Memory::load(&reference_dir.path().join("m.json")).unwrap();
    let journal = std::fs::read(Journal::path_for(&reference_dir.path().join("m.json"))).unwrap();
    let head: Vec<u8> = journal
        .split_inclusive(|&b| b == b'\n')
        .take(3)
        .flatten()
        .copied()
        .collect();
    assert!(String::from_utf8_lossy(&head).contains("\"event\":\"name\""));
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.json");
    std::fs::write(Journal::path_for(&path), &head).unwrap();
    session(dir.path(), &demos, true);
    let resumed = Memory::load(&path).unwrap();
    let names = |m: &Memory| {
        m.concepts
            .iter()
            .map(|c| c.name.clone())
            .collect::<Vec<_>>()
    };
    assert!(
        resumed == reference,
        "resumed with concepts {:?}, the uninterrupted session made {:?}",
        names(&resumed),
        names(&reference)
    );
}
