//! The main job, the whole loop: start `hil-sim` on pseudo-terminals with its plant and camera, teach it one
//! fold of the demos with the oracle teacher over the serial link (or CAN), have the device recall the
//! held-out demos on its own (compared with the host's own recall from the same memory), babble every concept
//! through the plant and camera, perform each open loop and have the device recognise the performance
//! ([`motor`]). [`run`] computes a [`DemoReport`] (drawing the plant through hil-sim); [`DemoReport::write`]
//! writes it ([`report`]).

pub mod motor;
pub mod report;

pub use motor::{MotorPhases, PerformanceReport};
pub use report::{ConceptSummary, DemoReport};

use std::ffi::OsStr;
use std::path::{Path, PathBuf};

use super::{recall, teach, DeviceRobot, RecallError, SessionError, Start, TeachConfig};
use crate::data::{self, DataError, Demo};
use crate::eval::folds;
use crate::learner::{Learner, LearnerConfig, Memory, MemoryError, OracleTeacher};
use crate::motor::camera::CameraClient;
use crate::progress::{Progress, Quiet};
use marionette_link::hil_sim::HilSim;
use marionette_link::signer::{read_key, write_new_key, KeyFileError};
use marionette_link::{self as link, ClientConfig, LaunchError, LinkError, Signer, READY_TIMEOUT};

/// What the main job runs.
#[derive(Clone, Debug)]
pub struct DemoConfig {
    /// The data's name in the report.
    pub dataset: String,
    /// Folder for the memory, its journal, the folds, hil-sim's links and the report.
    pub out: PathBuf,
    /// Folds of the split (as `eval` and `split` make them), at least 2.
    pub folds: usize,
    /// The held-out fold, below `folds`.
    pub fold: usize,
    /// Seed of the folds, the presentation order and the learner.
    pub seed: u64,
    /// Teach and recall over CAN (the emulated SLCAN adapter) instead of the serial link.
    pub can: bool,
    /// The hil-sim program.
    pub hil_sim: PathBuf,
    /// Babbling, performing, and hil-sim's speed-up (for the whole run).
    pub motor: MotorPhases,
    /// Say on stderr what happens with every demo.
    pub verbose: bool,
}

/// Where the main job reports how far each phase is: one [`Progress`] per phase.
pub trait Phases {
    /// The progress of the phase `name` (`teach`, `recall`, `babble`, `perform`), dropped when it ends.
    fn phase(&self, name: &'static str) -> Box<dyn Progress + '_>;
}

/// Phases reported to nobody.
#[derive(Clone, Copy, Debug, Default)]
pub struct QuietPhases;

impl Phases for QuietPhases {
    fn phase(&self, _name: &'static str) -> Box<dyn Progress + '_> {
        Box::new(Quiet)
    }
}

/// Why the main job stopped.
#[derive(Debug, thiserror::Error)]
pub enum DemoError {
    /// A fold the split cannot make.
    #[error("fold {fold} must be below folds {folds} (at least 2)")]
    Folds {
        /// Asked for.
        fold: usize,
        /// Folds.
        folds: usize,
    },
    /// A file of the run could not be written or removed.
    #[error("{what} {}", path.display())]
    Io {
        /// What was done.
        what: &'static str,
        /// The file or folder.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The folds could not be written.
    #[error(transparent)]
    Data(#[from] DataError),
    /// hil-sim did not start.
    #[error("starting hil-sim")]
    Launch(#[source] LaunchError),
    /// The link could not be opened.
    #[error(transparent)]
    Link(#[from] LinkError),
    /// The emulated device's key could not be made or read.
    #[error("the emulated device's key")]
    Key(#[source] KeyFileError),
    /// Teaching failed.
    #[error(transparent)]
    Session(#[from] SessionError),
    /// Recall through the device failed.
    #[error(transparent)]
    Recall(#[from] RecallError),
    /// The taught memory could not be read back or saved.
    #[error(transparent)]
    Memory(#[from] MemoryError),
    /// The camera could not be reached.
    #[error("the emulated camera")]
    Camera(#[source] crate::motor::MotorError),
    /// Babbling for, or performing, a concept failed.
    #[error("concept {concept:?}")]
    Motor {
        /// The concept.
        concept: String,
        /// What failed.
        #[source]
        source: crate::motor::MotorError,
    },
    /// The motor programs could not be uploaded.
    #[error("uploading the motor programs")]
    Robot(#[source] super::RobotError),
    /// hil-sim could not draw the plant.
    #[error("hil-sim could not draw the plant into {}: {why}", path.display())]
    Picture {
        /// The picture.
        path: PathBuf,
        /// hil-sim's message.
        why: String,
    },
}

/// The files [`run`] and [`DemoReport::write`] make afresh in the output folder whatever the data, replacing
/// any earlier ones: a command claims them first (`fsutil::Outputs`), with [`concept_files`] of every
/// concept the data may teach, so that none of them is a file it did not make.
pub const OUTPUT_FILES: [&str; 7] = [
    "train.jsonl",
    "test.jsonl",
    "memory.json",
    "memory.json.journal",
    "report.json",
    "report.md",
    report::PLANT_REST,
];

/// The pictures the run writes for a concept it performs: its Figure 8 and the plant mid-gesture.
pub fn concept_files(concept: &str) -> [String; 2] {
    [report::figure_name(concept), report::plant_name(concept)]
}

/// Starts hil-sim (in its provisioning state) with its links at `dir/serial` and `dir/can`, its plant's
/// camera at `dir/camera` and its clock `speed` times real time, and waits for its `ready` block (at most
/// [`READY_TIMEOUT`]); it is stopped (SIGTERM) when the handle drops.
pub fn start_emulator(program: &Path, dir: &Path, speed: f64) -> Result<HilSim, LaunchError> {
    let (serial, can, camera) = (dir.join("serial"), dir.join("can"), dir.join("camera"));
    let speed = speed.to_string();
    // In the provisioning state, as a board whose provisioning input is held at boot: the run gives it
    // its key first.
    let args = [
        OsStr::new("--serial"),
        serial.as_os_str(),
        OsStr::new("--can"),
        can.as_os_str(),
        OsStr::new("--camera"),
        camera.as_os_str(),
        OsStr::new("--speed"),
        OsStr::new(&speed),
        OsStr::new("--provisioning"),
    ];
    HilSim::spawn(program, args, READY_TIMEOUT)
}

/// Runs the main job on `demos`: writes the folds (`train.jsonl`, `test.jsonl`), the memory (with its
/// journal, both made afresh, and at the end its motor programs) and the plant's pictures into `cfg.out`,
/// and reports.
pub fn run(cfg: &DemoConfig, demos: &[Demo], phases: &dyn Phases) -> Result<DemoReport, DemoError> {
    let started = std::time::Instant::now();
    if !(cfg.fold < cfg.folds && cfg.folds >= 2) {
        return Err(DemoError::Folds {
            fold: cfg.fold,
            folds: cfg.folds,
        });
    }
    let io = |what, path: &Path| {
        let path = path.to_path_buf();
        move |source| DemoError::Io { what, path, source }
    };
    std::fs::create_dir_all(&cfg.out).map_err(io("creating", &cfg.out))?;
    let (train, test) = folds::split(
        demos,
        cfg.folds,
        cfg.fold,
        cfg.seed,
        crate::eval::order_seed(cfg.seed, cfg.fold, 0),
    );
    data::jsonl::save(&cfg.out.join("train.jsonl"), &train)?;
    data::jsonl::save(&cfg.out.join("test.jsonl"), &test)?;
    let memory_path = cfg.out.join("memory.json");
    // An earlier run's memory and pictures go (the caller claimed them as demo's own): a concept this
    // run does not perform leaves no stale picture beside the report.
    let mut stale = vec![memory_path.clone(), super::Journal::path_for(&memory_path)];
    for d in demos {
        stale.extend(concept_files(&d.concept).map(|f| cfg.out.join(f)));
    }
    stale.sort();
    stale.dedup();
    for p in stale {
        if p.exists() {
            std::fs::remove_file(&p).map_err(io("removing the previous", &p))?;
        }
    }
    let emu = start_emulator(&cfg.hil_sim, &cfg.out, cfg.motor.speed).map_err(DemoError::Launch)?;
    let port = if cfg.can { emu.can() } else { emu.serial() };
    let port = port.display().to_string();
    let mut client = link::open(&port, cfg.can, ClientConfig::default())?;
    // The emulated device is provisioned with the run's key (made once in the output folder), and from
    // then on every request is signed, as with a real controller.
    let key_path = cfg.out.join("device.key");
    let key = match read_key(&key_path) {
        Ok(key) => key,
        Err(KeyFileError::Read { source, .. }) if source.kind() == std::io::ErrorKind::NotFound => {
            write_new_key(&key_path).map_err(DemoError::Key)?
        }
        Err(e) => return Err(DemoError::Key(e)),
    };
    client.provision(&key)?;
    client.set_signer(Some(
        Signer::from_key_file(&key_path).map_err(DemoError::Key)?,
    ));
    let link_name = client.describe();
    if cfg.verbose {
        eprintln!(
            "hil-sim ready; teaching {} demos over {link_name}",
            train.len()
        );
    }
    let mut robot = DeviceRobot::new(client);
    // The learner seed `eval` uses on this fold, so the demo reproduces its learning.
    let memory = Memory::new(
        LearnerConfig::default(),
        crate::eval::learner_seed(cfg.seed, cfg.fold, 0),
    );
    // The perception is the new memory's (its rules' default), for teaching, recall and the host's check.
    let features = memory.features.clone();
    let mut teacher = OracleTeacher::new();
    let teach_cfg = TeachConfig {
        data_name: cfg.out.join("train.jsonl").display().to_string(),
        memory_path: memory_path.clone(),
        start: Start::Fresh,
        verbose: cfg.verbose,
    };
    let summary = teach(
        &teach_cfg,
        &train,
        memory,
        &mut robot,
        &mut teacher,
        &*phases.phase("teach"),
    )?;
    let report = recall(
        &mut robot.client,
        &test,
        &features,
        &*phases.phase("recall"),
    )?;
    let mut memory = Memory::load(&memory_path)?;
    let camera = CameraClient::connect(&cfg.out.join("camera").display().to_string())
        .map_err(DemoError::Camera)?;
    let performances = motor::run(
        &cfg.motor,
        &mut robot,
        &camera,
        &mut memory,
        &memory_path,
        phases,
    )?;
    drop(robot);
    drop(emu);
    let mut plant_pictures = vec![(
        "the plant at rest".to_string(),
        report::PLANT_REST.to_string(),
    )];
    report::plant_picture(
        &cfg.hil_sim,
        &motor::REST,
        &cfg.out.join(report::PLANT_REST),
    )?;
    for p in &performances {
        let file = report::plant_name(&p.concept);
        report::plant_picture(&cfg.hil_sim, &p.mid_pose, &cfg.out.join(&file))?;
        plant_pictures.push((format!("{} mid-gesture", p.concept), file));
    }
    let learner = Learner { memory };
    let mut same = 0;
    let mut host_ok = 0;
    for (d, (_, dev)) in test.iter().zip(&report.recognised) {
        let host = learner
            .recall(&features.extract(d))
            .and_then(|r| learner.memory.concept(r.concept))
            .map(|c| c.name.clone())
            .unwrap_or_default();
        same += usize::from(&host == dev);
        host_ok += usize::from(host == d.concept);
    }
    Ok(DemoReport {
        dataset: cfg.dataset.clone(),
        link: link_name,
        fold: cfg.fold,
        folds: cfg.folds,
        seed: cfg.seed,
        train: train.len(),
        device_host_agreement: same as f64 / test.len() as f64,
        host_accuracy: host_ok as f64 / test.len() as f64,
        concepts: summary.concepts,
        wm_size: summary.wm,
        ltm_size: summary.ltm,
        memory: report::summarise(&learner.memory),
        speed: cfg.motor.speed,
        performances_recognised: performances.iter().filter(|p| p.recognised()).count(),
        robot_seconds: performances
            .iter()
            .map(|p| p.robot_seconds_babbling + p.robot_seconds_practice)
            .sum(),
        performances,
        plant_pictures,
        elapsed_seconds: started.elapsed().as_secs_f64(),
        recall: report,
    })
}
