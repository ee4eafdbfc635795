//! Teach sessions (Figure 3 with a real device in the loop): each demonstration is scored by the device,
//! the learner searches with the device's ranking, the robot performs each guess, the teacher judges, and
//! the memory and the device's tables follow. Everything is journaled before it is acted on.

pub mod demo;
pub mod journal;
mod plan;
pub mod recall;
pub mod record;
mod robot;
mod session;
mod teachers;

use std::path::{Path, PathBuf};

pub use journal::{Entry, Journal, JournalError};
pub use recall::{recall, recall_with, DemoRecall, HostRejection, RecallError, RecallReport};
pub use record::{RecordError, Recording};
pub use robot::{BabbleProgress, BodyWatch, DeviceRobot, EarlyGuess, Robot, RobotError};
pub use session::{undo_path, Session, Source, LIVE};
pub use teachers::TerminalTeacher;

use crate::data::Demo;
use crate::hmm::HmmError;
use crate::learner::{LearnerConfig, Memory, MemoryError, Teacher};
use crate::progress::Progress;

/// Why a session stopped.
#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    /// The device failed.
    #[error(transparent)]
    Robot(#[from] RobotError),
    /// The memory file could not be read or written.
    #[error(transparent)]
    Memory(#[from] MemoryError),
    /// The journal could not be read or written.
    #[error(transparent)]
    Journal(#[from] JournalError),
    /// Learning failed.
    #[error("learning demo {id}")]
    Learn {
        /// The demo at fault.
        id: String,
        /// Why.
        #[source]
        source: HmmError,
    },
    /// `--resume` does not fit what is on disk.
    #[error("cannot resume: {0}")]
    Resume(String),
    /// The recording of a live session could not be read or written.
    #[error(transparent)]
    Record(#[from] RecordError),
}

/// What a session did.
#[derive(Clone, Debug, Default)]
pub struct SessionSummary {
    /// Demos learned in this run.
    pub learned: usize,
    /// The index of the first demo this run learned (after a resume, not 0).
    pub first_demo: usize,
    /// The teacher's first reinforcement per demo of this run.
    pub first_reinforcement: Vec<i8>,
    /// The punishments per demo of this run.
    pub punishments: Vec<usize>,
    /// Per demo of this run: the answer to "is this a new concept?" when the robot rejected it (a memory
    /// that rejects), else `None`.
    pub asked_new: Vec<Option<bool>>,
    /// Concepts, WM and LTM size at the end.
    pub concepts: usize,
    /// See `concepts`.
    pub wm: usize,
    /// See `concepts`.
    pub ltm: usize,
}

/// The memory at `path`, or a new one with `config`, its rules' perception and `seed` when the file does not
/// exist. Demos become frames by the memory's own perception ([`Memory::features`]).
pub fn open_memory(path: &Path, config: &LearnerConfig, seed: u64) -> Result<Memory, MemoryError> {
    if path.exists() {
        Memory::load(path)
    } else {
        Ok(Memory::new(config.clone(), seed))
    }
}

/// Whether a session starts afresh or goes on with an interrupted one.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Start {
    /// Teach every demo from the first (an existing memory is taught further).
    Fresh,
    /// Go on where the memory file of an interrupted session with the same data stopped, replaying what
    /// its journal recorded of the demo it was on.
    Resume,
}

/// What a teach session teaches and where it keeps its memory.
#[derive(Clone, Debug)]
pub struct TeachConfig {
    /// The data's name as the journal records it (a resume must name the same data).
    pub data_name: String,
    /// The memory file, saved after every demo; its journal lives beside it ([`Journal::path_for`]).
    pub memory_path: PathBuf,
    /// Afresh or resumed.
    pub start: Start,
    /// Say on stderr what the robot did with each guess (performed it, or had no program for it).
    pub verbose: bool,
}

/// Teaches `demos` in order, starting from `memory` (see [`open_memory`]).
pub fn teach(
    cfg: &TeachConfig,
    demos: &[Demo],
    memory: Memory,
    robot: &mut dyn Robot,
    teacher: &mut dyn Teacher,
    progress: &dyn Progress,
) -> Result<SessionSummary, SessionError> {
    let source = Source::File {
        name: &cfg.data_name,
        demos: demos.len(),
    };
    let mut session = Session::open(cfg, source, memory, robot, None)?;
    let first = session.next_index();
    progress.start(demos.len() as u64, first as u64);
    for d in &demos[first..] {
        progress.describe(&d.id);
        session.learn(d, None, teacher)?;
        progress.advance(1);
    }
    Ok(session.finish())
}

#[cfg(test)]
mod tests {
    use super::plan::{journaled_programs, restore_programs};
    use super::*;
    use crate::learner::{Concept, ConceptId};
    use crate::motor::mlp::{Mlp, TrainConfig};
    use crate::motor::{MotorProgram, CHANNELS};

    fn program(concept: ConceptId, us: u16) -> MotorProgram {
        MotorProgram {
            concept,
            rate_hz: 5,
            lead_in: 1,
            keyframes: vec![[us; CHANNELS]; 3],
            durations_ms: Vec::new(),
            scale: 0.5,
            offset: [300.0, 200.0],
            inverse: Mlp::train(
                &[vec![0.0, 0.0], vec![1.0, 1.0]],
                &[vec![1500.0; CHANNELS], vec![1600.0; CHANNELS]],
                &TrainConfig {
                    epochs: 2,
                    ..TrainConfig::default()
                },
            ),
        }
    }

    #[test]
    fn a_resumed_session_takes_the_journaled_motor_programs_instead_of_babbling_again() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.journal");
        let mut journal = Journal::open(&path).unwrap();
        // An older session's program is not this session's.
        journal
            .append(&Entry::Session {
                data: "old".into(),
                demos: 1,
                start_seen: 0,
            })
            .unwrap();
        journal
            .append(&Entry::Motor {
                demo: 0,
                program: Box::new(program(0, 1100)),
            })
            .unwrap();
        journal
            .append(&Entry::Session {
                data: "d".into(),
                demos: 4,
                start_seen: 1,
            })
            .unwrap();
        for (demo, p) in [(1, program(0, 1200)), (2, program(1, 1300))] {
            journal
                .append(&Entry::Motor {
                    demo,
                    program: Box::new(p),
                })
                .unwrap();
        }
        drop(journal);
        let programs = journaled_programs(&path).unwrap();
        assert_eq!(programs, vec![program(0, 1200), program(1, 1300)]);

        // The saved memory knows concept 0 (with its program) and 2; concept 1 is made again on replay.
        let mut memory = Memory::new(LearnerConfig::default(), 1);
        for (id, name) in [(0, "a"), (2, "c")] {
            memory.concepts.push(Concept {
                id,
                name: name.into(),
            });
        }
        memory.motor.set(program(0, 1400));
        restore_programs(&mut memory, &programs);
        assert_eq!(memory.motor.program(0), Some(&program(0, 1400)), "kept");
        assert!(memory.motor.program(1).is_none(), "no such concept yet");
        assert!(memory.motor.program(2).is_none(), "never babbled");
        memory.concepts.push(Concept {
            id: 1,
            name: "b".into(),
        });
        restore_programs(&mut memory, &programs);
        assert_eq!(memory.motor.program(1), Some(&program(1, 1300)));
    }
}

#[cfg(test)]
mod session_tests;
