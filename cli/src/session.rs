//! The session commands' arguments and their runs: `info`, `push`, `stop`, `teach`, `recall`.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, ValueEnum};

use crate::bar::Bar;
use crate::learn::{open_memory, PerceptionArgs};
use marionette_host::data;
use marionette_host::learner::reject::RejectConfig;
use marionette_host::learner::{LearnerConfig, Memory, OracleTeacher};
use marionette_host::teach::{
    recall_with, teach, DeviceRobot, HostRejection, Start, TeachConfig, TerminalTeacher,
};
use marionette_link::{self as link, AnyTransport, Client, ClientConfig};
use marionette_protocol::message::{
    ClockSource, DeviceInfo, Request, Response, StorageKind, TableKind,
};

/// How to reach the device.
#[derive(Args, Clone, Debug)]
pub struct LinkArgs {
    /// The device's serial port (or, with --can, the SLCAN adapter's port), e.g. /dev/ttyACM0.
    #[arg(long)]
    pub port: String,
    /// Talk CAN (ISO-TP) through an SLCAN adapter on --port instead of the serial protocol.
    #[arg(long)]
    pub can: bool,
    /// Milliseconds to wait for each reply before sending the command again.
    #[arg(long, default_value_t = 700)]
    pub timeout_ms: u64,
    /// The device's key file (`marionette keygen`): every request is signed with it, its counter kept in
    /// FILE.counter. Without it only open requests work on a provisioned device (hello, status, stop).
    #[arg(long, value_name = "FILE", env = "MARIONETTE_KEY")]
    pub key: Option<PathBuf>,
}

impl LinkArgs {
    /// The client's timeouts and retries.
    pub fn config(&self) -> ClientConfig {
        ClientConfig {
            timeout: std::time::Duration::from_millis(self.timeout_ms),
            ..ClientConfig::default()
        }
    }

    /// Opens the link and says hello, signed when there is a key.
    pub fn connect(&self) -> Result<Client<AnyTransport>> {
        let signer = self
            .key
            .as_deref()
            .map(link::Signer::from_key_file)
            .transpose()?;
        Ok(link::open_with(
            &self.port,
            self.can,
            self.config(),
            signer,
        )?)
    }
}

/// `marionette info`.
#[derive(Args, Debug)]
pub struct InfoArgs {
    #[command(flatten)]
    link: LinkArgs,
}

/// Prints the device's hello and its active tables.
pub fn run_info(a: &InfoArgs) -> Result<()> {
    let mut c = a.link.connect()?;
    let h = c.hello().clone();
    let caps = h.capacities;
    println!("device on {}", c.describe());
    println!(
        "protocol {} firmware {}.{}.{}",
        h.protocol_version, h.firmware_version.0, h.firmware_version.1, h.firmware_version.2
    );
    println!(
        "capacities: {} models of up to {} states in {} dimensions, {} servo channels, {} motor programs, model table {} B, motor table {} B, packets {} B",
        caps.max_models, caps.max_states, caps.max_dim, caps.channels, caps.max_programs, caps.max_model_table, caps.max_motor_table, caps.max_packet
    );
    match c.request(&Request::DeviceInfo) {
        Ok(Response::DeviceInfo(i)) => println!("{}", describe_info(&i)),
        // A firmware from before DeviceInfo cannot decode the request.
        Ok(_) | Err(link::LinkError::Refused { .. }) => {
            println!("board: not reported by this firmware")
        }
        Err(e) => return Err(e.into()),
    }
    for kind in [TableKind::Models, TableKind::Motor] {
        match c.table_status(kind)?.active {
            Some(t) => println!(
                "{kind:?} table: {} entries, {} bytes, CRC {:08x}, sequence {}",
                t.count, t.len, t.crc, t.sequence
            ),
            None => println!("{kind:?} table: none"),
        }
    }
    Ok(())
}

/// `info`'s lines about the board, its clock and its storage.
pub fn describe_info(i: &DeviceInfo) -> String {
    let clock = match i.clock {
        ClockSource::Host => "the host's clock".to_string(),
        ClockSource::CrystalPll => {
            format!("crystal through the PLL, {} MHz", i.core_hz / 1_000_000)
        }
        ClockSource::InternalPll => format!(
            "internal oscillator through the PLL, {} MHz (the crystal did not start)",
            i.core_hz / 1_000_000
        ),
        ClockSource::Internal => format!(
            "internal oscillator, {} MHz (the crystal and the PLL did not start)",
            i.core_hz / 1_000_000
        ),
    };
    let storage = match i.storage {
        StorageKind::Flash => "the chip's flash (tables survive a reset)",
        StorageKind::Volatile => {
            "volatile RAM (tables are lost at reset: the flash did not answer)"
        }
        StorageKind::File => "a file on the host",
    };
    format!(
        "board: {}\nclock: {clock}\nstorage: {storage}\nCAN: {}\nprovisioning input: {}",
        i.board,
        if i.can {
            "served"
        } else {
            "none (no controller answered)"
        },
        if i.provisioning {
            "asserted at boot"
        } else {
            "not asserted"
        },
    )
}

/// `marionette push`.
#[derive(Args, Debug)]
pub struct PushArgs {
    #[command(flatten)]
    link: LinkArgs,
    /// The memory file whose models to send.
    #[arg(long)]
    memory: PathBuf,
}

/// Sends a memory's tables, verified; the device keeps its previous tables if anything fails.
pub fn run_push(a: &PushArgs) -> Result<()> {
    let mem = Memory::load(&a.memory)?;
    let mut robot = DeviceRobot::new(a.link.connect()?);
    let sent = robot
        .push_models(&mem)
        .with_context(|| format!("pushing {}", a.memory.display()))?;
    let on_device = mem.models.len() - robot.left_out.len();
    if sent {
        println!(
            "sent {on_device} models ({} LTM prototypes, {} WM exemplars) to {}",
            mem.ltm_size(),
            on_device - mem.ltm_size(),
            robot.client.describe()
        );
    } else {
        println!("the memory holds no models: nothing sent");
    }
    if !robot.left_out.is_empty() {
        println!(
            "the device holds {} models: {} older WM exemplars were left out (ids {:?})",
            robot.client.capacities().max_models,
            robot.left_out.len(),
            robot.left_out
        );
    }
    Ok(())
}

/// `marionette stop`.
#[derive(Args, Debug)]
pub struct StopArgs {
    #[command(flatten)]
    link: LinkArgs,
}

/// Stops all motion at once.
pub fn run_stop(a: &StopArgs) -> Result<()> {
    a.link.connect()?.stop()?;
    println!("stopped");
    Ok(())
}

/// Who judges.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum TeacherKind {
    /// Rewards when the guess means the demo's `concept` (from the data file).
    Oracle,
    /// Asks a person on the terminal.
    Terminal,
}

/// `marionette teach`.
#[derive(Args, Debug)]
pub struct TeachArgs {
    #[command(flatten)]
    link: LinkArgs,
    /// Demonstrations to teach, in order (JSON Lines or a folder of $1 XML logs).
    #[arg(long)]
    data: PathBuf,
    /// Who judges the robot's guesses.
    #[arg(long, value_enum, default_value_t = TeacherKind::Oracle)]
    teacher: TeacherKind,
    /// The memory: taught further when it exists, created when not. The journal is FILE.journal.
    #[arg(long)]
    memory: PathBuf,
    /// Go on with an interrupted session (same data and memory).
    #[arg(long)]
    resume: bool,
    /// Seed of a new memory's learner.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// hil-sim's camera socket: every new concept gets a motor program by babbling (Figure 3, line 27).
    #[arg(long)]
    camera: Option<PathBuf>,
    /// The memory rejects from now on (recorded in it): every model table written from it carries its
    /// concepts' rejection thresholds, so the device answers "none of the concepts" where the best concept
    /// scores below its threshold (host/README.md, Rejection). When the robot rejects a demonstration, the
    /// teacher is asked first whether it is a new concept: yes makes one with no guess to punish, no lets
    /// the robot guess as it would without rejection. A memory that records it keeps rejecting without the
    /// flag.
    #[arg(long)]
    reject: bool,
}

/// Runs a teach session against the device.
pub fn run_teach(a: &TeachArgs, config: &LearnerConfig, perception: &PerceptionArgs) -> Result<()> {
    // The memory and its journal are updated in place: never the data, never through a symbolic link,
    // never a device node.
    let mut outputs = marionette_host::fsutil::Outputs::new("teach", false);
    outputs.input(&a.data)?;
    outputs.claim_in_place(&a.memory)?;
    outputs.claim_in_place(&marionette_host::teach::Journal::path_for(&a.memory))?;
    let demos = data::load(&a.data)?;
    let mut memory = open_memory(&a.memory, config, perception, a.seed)?;
    memory.features.check(&a.data, &demos)?;
    if a.reject {
        memory.reject.get_or_insert_with(RejectConfig::default);
    }
    let mut robot = DeviceRobot::new(a.link.connect()?);
    if let Some(c) = &a.camera {
        robot.camera = Some(marionette_host::motor::camera::CameraClient::connect(
            &c.to_string_lossy(),
        )?);
    }
    let mut oracle = OracleTeacher::new();
    for c in &memory.concepts {
        oracle.remember(c.id, &c.name);
    }
    let stdin = std::io::stdin();
    let mut terminal = TerminalTeacher::new(stdin.lock(), std::io::stderr(), &memory);
    let progress = Bar::demos();
    let cfg = TeachConfig {
        data_name: a.data.display().to_string(),
        memory_path: a.memory.clone(),
        start: if a.resume {
            Start::Resume
        } else {
            Start::Fresh
        },
        verbose: true,
    };
    let summary = match a.teacher {
        TeacherKind::Oracle => teach(&cfg, &demos, memory, &mut robot, &mut oracle, &progress)?,
        TeacherKind::Terminal => teach(&cfg, &demos, memory, &mut robot, &mut terminal, &progress)?,
    };
    drop(progress);
    let rewarded = summary
        .first_reinforcement
        .iter()
        .filter(|&&r| r > 0)
        .count();
    let punished: usize = summary.punishments.iter().sum();
    let asked = summary.asked_new.iter().flatten().count();
    let said_new = summary
        .asked_new
        .iter()
        .filter(|a| **a == Some(true))
        .count();
    let question = if asked > 0 {
        format!("; asked \"a new concept?\" {asked} times (yes {said_new})")
    } else {
        String::new()
    };
    println!(
        "taught demos {}..{} of {}: first guess rewarded {rewarded} times, {punished} punishments{question}; {} concepts, WM {}, LTM {}; memory {}",
        summary.first_demo,
        summary.first_demo + summary.learned,
        a.data.display(),
        summary.concepts,
        summary.wm,
        summary.ltm,
        a.memory.display()
    );
    if !robot.left_out.is_empty() {
        println!(
            "the device could not hold {} older WM exemplars",
            robot.left_out.len()
        );
    }
    Ok(())
}

/// `marionette recall`.
#[derive(Args, Debug)]
pub struct RecallArgs {
    #[command(flatten)]
    link: LinkArgs,
    /// Demonstrations to recognise (their `concept` is only used to score the device).
    #[arg(long)]
    data: PathBuf,
    /// Print one JSON object on stdout.
    #[arg(long)]
    json: bool,
    /// Answer "unknown" (no concept) where the best concept scores below its threshold, calibrated from
    /// the training demos of --memory (host/README.md, Rejection), deciding on the device's scores as the
    /// device does; `--json` then has `recognized_as: null`. Without it the device's own answer is
    /// reported, which rejects too when the memory it was taught records rejection (`teach --reject`).
    #[arg(long, requires = "memory")]
    reject: bool,
    /// The memory the device was taught (its tables), whose thresholds --reject uses.
    #[arg(long, value_name = "FILE")]
    memory: Option<PathBuf>,
}

/// Runs `recall`.
pub fn run_recall(a: &RecallArgs, perception: &PerceptionArgs) -> Result<()> {
    let demos = data::load(&a.data)?;
    let memory = a.memory.as_deref().map(Memory::load).transpose()?;
    let features = match (&memory, &a.memory) {
        (Some(m), Some(path)) => perception.of_memory(m, path)?,
        _ => perception.apply(&LearnerConfig::default().default_features())?,
    };
    features.check(&a.data, &demos)?;
    let mut c = a.link.connect()?;
    if c.table_status(TableKind::Models)?.active.is_none() {
        anyhow::bail!(
            "{}: the device has no model table; teach it or `marionette push` a memory first",
            c.describe()
        );
    }
    let rejection = match (&memory, a.reject) {
        (Some(m), true) => Some(HostRejection::calibrate(m, m.reject.unwrap_or_default())),
        _ => None,
    };
    let progress = Bar::demos();
    let report = recall_with(&mut c, &demos, &features, rejection.as_ref(), &progress)?;
    drop(progress);
    if a.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!(
            "recognised {:.2} % of {} demos of {} on {}",
            100.0 * report.accuracy,
            report.demos,
            a.data.display(),
            c.describe()
        );
        if let Some(rule) = &report.rejection {
            println!("{} of them unknown (rejected: {rule})", report.rejected);
        }
    }
    Ok(())
}
