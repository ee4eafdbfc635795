//! The robot as a teach session sees it: something that scores demonstrations, performs concepts and keeps
//! its tables in step with the memory. [`DeviceRobot`] is the real controller behind a link.

use crate::hmm::Sequence;
use crate::learner::{ConceptId, Memory, ModelId};
use crate::tables::{model_table_for, TableBuildError};
use marionette_link::{Client, LinkError, Transport};
use marionette_protocol::message::TableKind;

/// Why the robot failed.
#[derive(Debug, thiserror::Error)]
pub enum RobotError {
    /// The link failed.
    #[error(transparent)]
    Link(#[from] LinkError),
    /// The memory does not fit the device's tables.
    #[error(transparent)]
    Table(#[from] TableBuildError),
    /// The memory's motor programs do not make a motor table.
    #[error(transparent)]
    Motor(#[from] crate::motor::MotorError),
    /// The device holds another table than the one sent.
    #[error(
        "{link}: after the upload the device's {kind:?} table has CRC {got:08x}, not {want:08x}"
    )]
    Verify {
        /// The link.
        link: String,
        /// Which table.
        kind: TableKind,
        /// What we sent.
        want: u32,
        /// What it holds.
        got: u32,
    },
}

/// The robot's best guess while a demonstration is still coming in (the device's `Guess`).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct EarlyGuess {
    /// Frames scored so far.
    pub frames: u32,
    /// The leading model's concept (by the device's recall rule), when it names one.
    pub concept: Option<ConceptId>,
    /// That concept's name as the device holds it.
    pub name: String,
    /// The leading model.
    pub model: ModelId,
    /// Its log-likelihood of the frames so far.
    pub log_likelihood: f64,
    /// How far the leader's calibrated score (log-likelihood per frame unless the table calibrates
    /// otherwise) is ahead of the best model of any other concept; `None` when no other concept competes
    /// or the robot does not report it.
    pub margin: Option<f64>,
}

/// How far babbling for a new concept has got, for a progress view ([`BodyWatch::babbling`]).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct BabbleProgress {
    /// The concept babbled for.
    pub concept: ConceptId,
    /// Goals on its path babbling is done with (reached or given up); 0 while it starts.
    pub goals_done: usize,
    /// Goals in all (0 until the first is done: the path's ends add some).
    pub goals: usize,
    /// Goals reached within tolerance.
    pub reached: usize,
    /// Practice performances of the made program played.
    pub practised: usize,
    /// Practice performances in all.
    pub practice_rounds: usize,
    /// Robot time the plays took so far (device seconds).
    pub robot_seconds: f64,
    /// Babbling for this concept is over.
    pub done: bool,
}

/// Someone shown what the robot's body does (a page): the camera's view of the hand while it performs,
/// and babbling's progress. Called from the session's thread, between the steps it watches.
pub trait BodyWatch: Send + Sync {
    /// The robot plays `concept`'s program; `frames` came from the camera since the last call (the first
    /// call of a performance has none: it starts).
    fn performing(&self, concept: ConceptId, frames: &[crate::motor::camera::CameraFrame]) {
        let _ = (concept, frames);
    }
    /// Babbling for a new concept got a step further.
    fn babbling(&self, progress: &BabbleProgress) {
        let _ = progress;
    }
}

/// A robot in a teach session.
pub trait Robot {
    /// `log P(x | λ)` for every model the robot holds.
    fn score(&mut self, x: &Sequence) -> Result<Vec<(ModelId, f64)>, RobotError>;
    /// Starts scoring a demonstration frame by frame as it is made, with a guess after every
    /// `report_every` frames; `Ok(false)` when this robot cannot (then [`Robot::score`] it at the end).
    fn stream_begin(&mut self, _dim: usize, _report_every: u16) -> Result<bool, RobotError> {
        Ok(false)
    }
    /// One more frame of the streamed demonstration, and the guess when one is due.
    fn stream_frame(&mut self, _frame: &[f64]) -> Result<Option<EarlyGuess>, RobotError> {
        Ok(None)
    }
    /// Ends the streamed demonstration: the scores of every model, exactly as [`Robot::score`] of its
    /// frames would give them.
    fn stream_end(&mut self) -> Result<Vec<(ModelId, f64)>, RobotError> {
        Ok(Vec::new())
    }
    /// Performs a concept; `Ok(false)` when the robot has no motor program for it.
    fn perform(&mut self, concept: ConceptId) -> Result<bool, RobotError>;
    /// Brings the robot's tables in step with `memory`.
    fn sync(&mut self, memory: &Memory) -> Result<(), RobotError>;
    /// Makes motor programs (by babbling) for concepts that have none, into `memory` (Figure 3, line 27),
    /// handing each to `made` as soon as it is made. A robot without a camera makes none.
    fn babble_new(
        &mut self,
        _memory: &mut Memory,
        _made: &mut dyn FnMut(&crate::motor::MotorProgram),
    ) -> Result<(), RobotError> {
        Ok(())
    }
}

/// The marionette's controller over a link.
pub struct DeviceRobot<T: Transport> {
    /// The connected client.
    pub client: Client<T>,
    uploaded: Option<u32>,
    /// Concepts whose motor program the device holds, and how long each plays.
    programs: Vec<(ConceptId, std::time::Duration)>,
    /// Exemplars the last sync could not fit (oldest first).
    pub left_out: Vec<ModelId>,
    /// The camera babbling watches the hand with; without one no concept gets a motor program.
    pub camera: Option<crate::motor::camera::CameraClient>,
    /// The demonstration being streamed: its frames so far and how often the device reports.
    stream: Option<(Vec<Vec<f32>>, u16)>,
    /// How many times faster than real time the device's clock runs (`hil-sim --speed`; 1 for a board).
    pub speed: f64,
    /// Shown the camera's view of the hand while the robot performs, and babbling's progress.
    pub watch: Option<std::sync::Arc<dyn BodyWatch>>,
}

fn scores_of(ranking: &marionette_protocol::message::Ranking) -> Vec<(ModelId, f64)> {
    ranking
        .scores
        .iter()
        .map(|s| (s.model_id as ModelId, s.log_likelihood as f64))
        .collect()
}

impl<T: Transport> DeviceRobot<T> {
    /// A robot behind `client`.
    pub fn new(client: Client<T>) -> Self {
        DeviceRobot {
            client,
            uploaded: None,
            programs: Vec::new(),
            left_out: Vec::new(),
            camera: None,
            stream: None,
            speed: 1.0,
            watch: None,
        }
    }

    /// Uploads the memory's model table when it differs from what was last sent, then checks that the device
    /// holds exactly it. On failure the device keeps its previous table.
    pub fn push_models(&mut self, memory: &Memory) -> Result<bool, RobotError> {
        let built = model_table_for(memory, self.client.capacities())?;
        self.left_out = built.left_out.clone();
        if memory.models.is_empty() {
            return Ok(false);
        }
        let crc = marionette_protocol::crc32(&built.bytes);
        if self.uploaded == Some(crc) {
            return Ok(false);
        }
        let sent = self.client.upload(TableKind::Models, &built.bytes)?;
        let got = self
            .client
            .table_status(TableKind::Models)?
            .active
            .map_or(0, |a| a.crc);
        if got != sent.crc {
            return Err(RobotError::Verify {
                link: self.client.describe(),
                kind: TableKind::Models,
                want: sent.crc,
                got,
            });
        }
        self.uploaded = Some(crc);
        Ok(true)
    }

    /// Uploads the memory's motor programs (from babbling) unless the device already holds exactly them.
    pub fn push_motor(&mut self, memory: &Memory) -> Result<(), RobotError> {
        if memory.motor.is_empty() {
            return Ok(());
        }
        let table = crate::motor::motor_table_for(&memory.motor)?;
        // Asked every time: babbling and performing upload their own scratch tables.
        if !self.client.holds(TableKind::Motor, &table)? {
            let sent = self.client.upload(TableKind::Motor, &table)?;
            let got = self
                .client
                .table_status(TableKind::Motor)?
                .active
                .map_or(0, |a| a.crc);
            if got != sent.crc {
                return Err(RobotError::Verify {
                    link: self.client.describe(),
                    kind: TableKind::Motor,
                    want: sent.crc,
                    got,
                });
            }
        }
        self.programs = memory
            .motor
            .programs
            .iter()
            .map(|p| (p.concept, p.duration()))
            .collect();
        Ok(())
    }
}

impl<T: Transport> Robot for DeviceRobot<T> {
    fn score(&mut self, x: &Sequence) -> Result<Vec<(ModelId, f64)>, RobotError> {
        let frames: Vec<Vec<f32>> = x
            .frames()
            .map(|f| f.iter().map(|&v| v as f32).collect())
            .collect();
        Ok(scores_of(&self.client.score(&frames)?))
    }

    fn stream_begin(&mut self, dim: usize, report_every: u16) -> Result<bool, RobotError> {
        self.stream = None;
        if self.uploaded.is_none() {
            // No model table: nothing to score.
            return Ok(false);
        }
        self.client.demo_begin(dim, report_every)?;
        self.stream = Some((Vec::new(), report_every));
        Ok(true)
    }

    fn stream_frame(&mut self, frame: &[f64]) -> Result<Option<EarlyGuess>, RobotError> {
        let Some((frames, every)) = self.stream.as_mut() else {
            return Ok(None);
        };
        let f: Vec<f32> = frame.iter().map(|&v| v as f32).collect();
        frames.push(f.clone());
        let due = *every > 0 && frames.len().is_multiple_of(*every as usize);
        let guess = self.client.demo_frame(&f, due)?;
        Ok(guess.map(|g| EarlyGuess {
            frames: g.frames,
            concept: g.recognized.map(|c| c as ConceptId),
            name: g.name.to_string(),
            model: g.score.model_id as ModelId,
            log_likelihood: g.score.log_likelihood as f64,
            // +inf when no other concept competes: no margin to show.
            margin: g.margin.is_finite().then_some(g.margin as f64),
        }))
    }

    fn stream_end(&mut self) -> Result<Vec<(ModelId, f64)>, RobotError> {
        let Some((frames, _)) = self.stream.take() else {
            return Ok(Vec::new());
        };
        let ranking = self.client.demo_end()?;
        if ranking.frames as usize == frames.len() {
            return Ok(scores_of(&ranking));
        }
        // A frame was lost on the way: the whole demo again, as `score` sends it.
        Ok(scores_of(&self.client.score(&frames)?))
    }

    fn perform(&mut self, concept: ConceptId) -> Result<bool, RobotError> {
        let Some(&(_, duration)) = self.programs.iter().find(|p| p.0 == concept) else {
            return Ok(false);
        };
        let speed = self.speed.max(1.0);
        let start = std::time::Instant::now();
        self.client.play(concept as u16)?;
        let shown = self.camera.as_ref().zip(self.watch.as_deref());
        if let Some((_, w)) = shown {
            w.performing(concept, &[]);
        }
        // Feed the watchdog until the program is over (it would walk the strings to rest otherwise), every
        // 100 ms of the device's time, and show the camera's frames as they come.
        let end = start + duration.div_f64(speed);
        // With a camera, until its clock (the device's, in hil-sim) says the program is over too: a busy
        // machine slows the emulator below `speed` (at most twice the program's wall time more).
        let cam_start = self
            .camera
            .as_ref()
            .and_then(|c| c.newest_t_ms())
            .map(|t| t.0);
        let give_up = end + duration.div_f64(speed) * 2;
        let camera_behind = |c: &Option<crate::motor::camera::CameraClient>| {
            let newest = c.as_ref().and_then(|c| c.newest_t_ms()).map(|t| t.0);
            matches!((cam_start, newest), (Some(a), Some(b)) if b < a + duration.as_secs_f64() * 1000.0)
        };
        let mut from = start;
        while std::time::Instant::now() < end
            || (camera_behind(&self.camera) && std::time::Instant::now() < give_up)
        {
            std::thread::sleep(std::time::Duration::from_secs_f64(
                crate::motor::device_body::FEED_MS / 1000.0 / speed,
            ));
            self.client.keep_alive()?;
            if let Some((camera, w)) = shown {
                let frames = camera.since(from);
                if let Some(last) = frames.last() {
                    from = last.received + std::time::Duration::from_nanos(1);
                }
                w.performing(concept, &frames);
            }
        }
        Ok(true)
    }

    fn sync(&mut self, memory: &Memory) -> Result<(), RobotError> {
        self.push_models(memory)?;
        self.push_motor(memory)
    }

    fn babble_new(
        &mut self,
        memory: &mut Memory,
        made: &mut dyn FnMut(&crate::motor::MotorProgram),
    ) -> Result<(), RobotError> {
        use crate::motor::{babble::observe, device_body::DeviceBody, perform};
        let Some(camera) = &self.camera else {
            return Ok(());
        };
        let cfg = perform::PlanConfig::default();
        let rest = [1500; crate::motor::CHANNELS];
        let new: Vec<ConceptId> = memory
            .concepts
            .iter()
            .filter(|c| memory.motor.program(c.id).is_none())
            .map(|c| c.id)
            .collect();
        for id in new {
            let Some(hmm) = perform::concept_hmm(memory, id).cloned() else {
                continue;
            };
            let mut body = Watched {
                body: DeviceBody::new(&mut self.client, camera, self.speed),
                watch: self.watch.as_deref(),
                progress: BabbleProgress {
                    concept: id,
                    goals_done: 0,
                    goals: 0,
                    reached: 0,
                    practised: 0,
                    practice_rounds: cfg.rehearsals + 1,
                    robot_seconds: 0.0,
                    done: false,
                },
            };
            body.show();
            let centre = observe(&mut body, rest, cfg.babble.rate_hz)?;
            let mut known = std::mem::take(&mut memory.motor.body);
            let learner = crate::learner::Learner {
                memory: memory.clone(),
            };
            let learned = perform::learn_program(
                &mut body,
                id,
                &hmm,
                perform::Start {
                    pose: rest,
                    seen: centre,
                },
                &mut known,
                &cfg,
                &perform::recognised_by(&learner, id),
            );
            memory.motor.body = known;
            let (program, _) = learned?;
            body.progress.done = true;
            body.show();
            made(&program);
            memory.motor.set(program);
        }
        Ok(())
    }
}

/// A body whose babbling is shown to a [`BodyWatch`]: its steps, and the robot time its plays took.
struct Watched<'w, B> {
    body: B,
    watch: Option<&'w dyn BodyWatch>,
    progress: BabbleProgress,
}

impl<B> Watched<'_, B> {
    fn show(&self) {
        if let Some(w) = self.watch {
            w.babbling(&self.progress);
        }
    }
}

impl<B: crate::motor::Body> crate::motor::Body for Watched<'_, B> {
    fn play(
        &mut self,
        keyframes: &[crate::motor::Pose],
        durations_ms: &[u16],
        tail_ms: f64,
    ) -> Result<Vec<crate::motor::Frame>, crate::motor::MotorError> {
        let frames = self.body.play(keyframes, durations_ms, tail_ms)?;
        let gesture_ms: f64 = durations_ms[..durations_ms.len().saturating_sub(1)]
            .iter()
            .map(|&d| d as f64)
            .sum();
        self.progress.robot_seconds += (gesture_ms + tail_ms) / 1000.0;
        Ok(frames)
    }

    fn babbled(&mut self, step: crate::motor::BabbleStep) {
        use crate::motor::BabbleStep;
        let p = &mut self.progress;
        match step {
            BabbleStep::Goal {
                done,
                goals,
                reached,
            } => (p.goals_done, p.goals, p.reached) = (done, goals, reached),
            BabbleStep::Practice { done, rounds } => {
                (p.practised, p.practice_rounds) = (done, rounds)
            }
        }
        self.show();
    }
}
