//! The main job's motor phases, after teaching and recall: babble every concept through the device and
//! its camera (its program saved into the memory), then perform each one open loop and have the device
//! recognise what the camera saw, as it recognises a demonstration.

use std::path::Path;
use std::time::Instant;

use serde::Serialize;

use super::{DemoError, Phases};
use crate::learner::{ConceptId, Learner, Memory};
use crate::motor::babble::observe;
use crate::motor::camera::CameraClient;
use crate::motor::device_body::DeviceBody;
use crate::motor::perform::{
    concept_hmm, learn_program, paths_svg, perceive, perform, recognised_by, Performance,
    PlanConfig, Start,
};
use crate::motor::{MotorError, Pose, CHANNELS};
use crate::teach::DeviceRobot;
use marionette_link::Transport;

/// The pose babbling starts from: every servo at its middle.
pub const REST: Pose = [1500; CHANNELS];

/// What the motor phases do.
#[derive(Clone, Debug)]
pub struct MotorPhases {
    /// Planning, babbling, the inverse model and practice.
    pub plan: PlanConfig,
    /// Babble and perform only the first this many concepts (in the memory's order); all when `None`.
    pub concepts: Option<usize>,
    /// The device's clock runs this many times faster than real time (`hil-sim --speed`).
    pub speed: f64,
}

/// One concept's motor figures.
#[derive(Clone, Debug, Serialize)]
pub struct PerformanceReport {
    /// The concept.
    pub concept: String,
    /// The measure of the performance against its target (see `perform::rms_error_fraction`).
    pub rms_error_fraction: f64,
    /// What the device recognised in the performance (by its table's rule); `None`: nothing.
    pub recognized_as: Option<String>,
    /// What the host's learner recognises in it, from the same memory.
    pub host_recognized_as: Option<String>,
    /// Robot (device clock) time spent babbling, seconds.
    pub robot_seconds_babbling: f64,
    /// Robot time spent practising the program after babbling, seconds.
    pub robot_seconds_practice: f64,
    /// Poses tried while babbling.
    pub babbling_steps: usize,
    /// Goals a pose known from earlier concepts reached without babbling.
    pub goals_known: usize,
    /// Temporary goals reached within the tolerance, of `goals`.
    pub goals_reached: usize,
    /// Temporary goals.
    pub goals: usize,
    /// Keyframes of the program.
    pub keyframes: usize,
    /// How long the program plays, seconds (its lead-in included).
    pub program_seconds: f64,
    /// Wall time of babbling, practice and the performance, seconds.
    pub wall_seconds: f64,
    /// Programs played again because a feed of the device's watchdog may have come too late (the host
    /// was not scheduled in time; see `device_body::LATE_FEED_RETRIES`).
    pub late_feeds: usize,
    /// The pose half way through the gesture (the plant's picture mid-gesture).
    pub mid_pose: Pose,
    /// The target and performed paths (the demonstrations' frame), for Figure 8.
    #[serde(skip)]
    pub paths: (Vec<[f64; 2]>, Vec<[f64; 2]>),
}

impl PerformanceReport {
    /// Figure 8 of the paper for this concept: target against performed path.
    pub fn figure(&self) -> String {
        paths_svg(&self.concept, &self.paths.0, &self.paths.1)
    }

    /// True when the device recognised the performance as its concept.
    pub fn recognised(&self) -> bool {
        self.recognized_as.as_deref() == Some(self.concept.as_str())
    }
}

/// The concepts the phases work on: those with a model, in the memory's order.
fn chosen(memory: &Memory, most: Option<usize>) -> Vec<(ConceptId, String)> {
    memory
        .concepts
        .iter()
        .filter(|c| concept_hmm(memory, c.id).is_some())
        .take(most.unwrap_or(usize::MAX))
        .map(|c| (c.id, c.name.clone()))
        .collect()
}

/// Babbles for every chosen concept (saving the memory at `memory_path` after each), uploads the
/// programs to the device, then performs each one and has the device recognise it.
pub fn run<T: Transport>(
    cfg: &MotorPhases,
    robot: &mut DeviceRobot<T>,
    camera: &CameraClient,
    memory: &mut Memory,
    memory_path: &Path,
    phases: &dyn Phases,
) -> Result<Vec<PerformanceReport>, DemoError> {
    let concepts = chosen(memory, cfg.concepts);
    let mut made = Vec::new();
    {
        let progress = phases.phase("babble");
        progress.start(concepts.len() as u64, 0);
        for (id, name) in &concepts {
            progress.describe(name);
            let hmm = concept_hmm(memory, *id).expect("chosen").clone();
            let wall = Instant::now();
            let mut body = DeviceBody::new(&mut robot.client, camera, cfg.speed);
            let centre = observe(&mut body, REST, cfg.plan.babble.rate_hz).map_err(motor(name))?;
            let mut known = std::mem::take(&mut memory.motor.body);
            let learner = Learner {
                memory: memory.clone(),
            };
            let learned = learn_program(
                &mut body,
                *id,
                &hmm,
                Start {
                    pose: REST,
                    seen: centre,
                },
                &mut known,
                &cfg.plan,
                &recognised_by(&learner, *id),
            );
            memory.motor.body = known;
            let late = body.late_feeds;
            let (program, report) = learned.map_err(motor(name))?;
            memory.motor.set(program);
            // Saved after each concept: an interrupted run keeps what it learned.
            memory.save(memory_path)?;
            made.push((report, wall.elapsed().as_secs_f64(), late));
            progress.advance(1);
        }
    }
    // The device holds every program, as after a teach session with a camera.
    robot.push_motor(memory).map_err(DemoError::Robot)?;
    let learner = Learner {
        memory: memory.clone(),
    };
    let progress = phases.phase("perform");
    progress.start(concepts.len() as u64, 0);
    let mut out = Vec::new();
    for ((id, name), (babbled, babble_wall, late)) in concepts.iter().zip(made) {
        progress.describe(name);
        let program = memory.motor.program(*id).expect("babbled").clone();
        let hmm = concept_hmm(memory, *id).expect("chosen");
        let wall = Instant::now();
        let mut body = DeviceBody::new(&mut robot.client, camera, cfg.speed);
        let p: Performance = perform(&mut body, &program, hmm).map_err(motor(name))?;
        let late = late + body.late_feeds;
        let seen = perceive(&p.performed, &memory.features);
        let frames: Vec<Vec<f32>> = seen
            .frames()
            .map(|f| f.iter().map(|&v| v as f32).collect())
            .collect();
        let device = robot.client.score(&frames).map_err(DemoError::Link)?;
        let host = learner
            .recall(&seen)
            .and_then(|r| learner.memory.concept(r.concept))
            .map(|c| c.name.clone());
        let gesture = &program.keyframes[program.lead_in.min(program.keyframes.len() - 1)..];
        out.push(PerformanceReport {
            concept: name.clone(),
            rms_error_fraction: p.rms_error_fraction,
            recognized_as: Some(device.best_name.to_string()).filter(|n| !n.is_empty()),
            host_recognized_as: host,
            robot_seconds_babbling: babbled.body_seconds,
            robot_seconds_practice: babbled.rehearsal_seconds,
            babbling_steps: babbled.steps,
            goals_known: babbled.known_goals,
            goals_reached: babbled.reached,
            goals: babbled.goal_errors.len(),
            keyframes: program.keyframes.len(),
            program_seconds: program.duration().as_secs_f64(),
            wall_seconds: babble_wall + wall.elapsed().as_secs_f64(),
            late_feeds: late,
            mid_pose: gesture[gesture.len() / 2],
            paths: (p.target, p.performed),
        });
        progress.advance(1);
    }
    Ok(out)
}

fn motor(concept: &str) -> impl FnOnce(MotorError) -> DemoError + '_ {
    move |source| DemoError::Motor {
        concept: concept.to_string(),
        source,
    }
}
