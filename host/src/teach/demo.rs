//! The main job: start `hil-sim` on pseudo-terminals, teach it one fold of the demos with the oracle teacher
//! over the serial link (or CAN), have the device recall the held-out demos on its own, and compare with the
//! host's own recall from the same memory. [`run`] computes a [`DemoReport`]; [`DemoReport::write`] writes it.

use std::ffi::OsStr;
use std::path::{Path, PathBuf};

use serde::Serialize;

use super::{
    recall, teach, DeviceRobot, RecallError, RecallReport, SessionError, Start, TeachConfig,
};
use crate::data::{self, DataError, Demo, FeatureConfig};
use crate::eval::folds;
use crate::learner::{Learner, LearnerConfig, Memory, MemoryError, OracleTeacher};
use crate::progress::Quiet;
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
    /// The taught memory could not be read back.
    #[error(transparent)]
    Memory(#[from] MemoryError),
}

/// What the main job reports.
#[derive(Debug, Serialize)]
pub struct DemoReport {
    /// The data's name.
    pub dataset: String,
    /// The link taught over.
    pub link: String,
    /// The held-out fold.
    pub fold: usize,
    /// Folds.
    pub folds: usize,
    /// The seed.
    pub seed: u64,
    /// Demos taught.
    pub train: usize,
    /// The device's recall of the held-out demos.
    pub recall: RecallReport,
    /// Fraction of test demos that the device and the host's own recall give the same concept.
    pub device_host_agreement: f64,
    /// The host's recall accuracy from the same memory.
    pub host_accuracy: f64,
    /// Concepts at the end.
    pub concepts: usize,
    /// WM exemplars at the end.
    pub wm_size: usize,
    /// LTM prototypes at the end.
    pub ltm_size: usize,
    /// Wall time of the run.
    pub seconds: f64,
}

/// The files [`run`] and [`DemoReport::write`] make afresh in the output folder, replacing any earlier
/// ones: a command claims them first (`fsutil::Outputs`), so that none of them is a file it did not make.
pub const OUTPUT_FILES: [&str; 6] = [
    "train.jsonl",
    "test.jsonl",
    "memory.json",
    "memory.json.journal",
    "report.json",
    "report.md",
];

/// Starts hil-sim (in its provisioning state) with its links at `dir/serial` and `dir/can` and waits for its `ready` block (at most
/// [`READY_TIMEOUT`]); it is stopped (SIGTERM) when the handle drops.
pub fn start_emulator(program: &Path, dir: &Path) -> Result<HilSim, LaunchError> {
    let (serial, can) = (dir.join("serial"), dir.join("can"));
    // In the provisioning state, as a board whose provisioning input is held at boot: the run gives it
    // its key first.
    let args = [
        OsStr::new("--serial"),
        serial.as_os_str(),
        OsStr::new("--can"),
        can.as_os_str(),
        OsStr::new("--provisioning"),
    ];
    HilSim::spawn(program, args, READY_TIMEOUT)
}

/// Runs the main job on `demos`: writes the folds (`train.jsonl`, `test.jsonl`) and the memory (with its
/// journal, both made afresh) into `cfg.out`, and reports.
pub fn run(cfg: &DemoConfig, demos: &[Demo]) -> Result<DemoReport, DemoError> {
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
    for p in [memory_path.clone(), super::Journal::path_for(&memory_path)] {
        if p.exists() {
            std::fs::remove_file(&p).map_err(io("removing the previous", &p))?;
        }
    }
    let emu = start_emulator(&cfg.hil_sim, &cfg.out).map_err(DemoError::Launch)?;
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
    eprintln!(
        "hil-sim ready; teaching {} demos over {link_name}",
        train.len()
    );
    let mut robot = DeviceRobot::new(client);
    let features = FeatureConfig::default();
    // The learner seed `eval` uses on this fold, so the demo reproduces its learning.
    let memory = Memory::new(
        LearnerConfig::default(),
        crate::eval::learner_seed(cfg.seed, cfg.fold, 0),
    );
    let mut teacher = OracleTeacher::new();
    let teach_cfg = TeachConfig {
        data_name: cfg.out.join("train.jsonl").display().to_string(),
        features: features.clone(),
        memory_path: memory_path.clone(),
        start: Start::Fresh,
    };
    let summary = teach(&teach_cfg, &train, memory, &mut robot, &mut teacher, &Quiet)?;
    eprintln!("recalling {} held-out demos through the device", test.len());
    let report = recall(&mut robot.client, &test, &features, &Quiet)?;
    drop(robot);
    drop(emu);
    let learner = Learner {
        memory: Memory::load(&memory_path)?,
    };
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
        seconds: started.elapsed().as_secs_f64(),
        recall: report,
    })
}

impl DemoReport {
    /// Writes `report.json` and `report.md` into `dir`.
    pub fn write(&self, dir: &Path) -> Result<(), DemoError> {
        let json = serde_json::to_vec_pretty(self).expect("a report serialises");
        let path = dir.join("report.json");
        crate::fsutil::write_atomic(&path, &json).map_err(|source| DemoError::Io {
            what: "writing",
            path,
            source,
        })?;
        let path = dir.join("report.md");
        crate::fsutil::write_atomic(&path, self.markdown().as_bytes()).map_err(|source| {
            DemoError::Io {
                what: "writing",
                path,
                source,
            }
        })
    }

    /// The report as Markdown.
    pub fn markdown(&self) -> String {
        format!(
            "# Teach and recall through the emulated controller\n\n\
             Data {}, fold {} of {} (seed {}): {} demos taught over {} with the oracle teacher, {} held out.\n\n\
             | | value |\n|---|---|\n| device recall accuracy | {:.2} % |\n| host recall accuracy (same memory) | {:.2} % |\n\
             | device and host recognise the same concept | {:.2} % |\n| concepts / WM / LTM | {} / {} / {} |\n| seconds | {:.1} |\n",
            crate::eval::report::md_text(&self.dataset), self.fold, self.folds, self.seed, self.train, self.link, self.recall.demos,
            100.0 * self.recall.accuracy, 100.0 * self.host_accuracy, 100.0 * self.device_host_agreement,
            self.concepts, self.wm_size, self.ltm_size, self.seconds
        )
    }
}
