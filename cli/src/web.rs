//! `marionette web`: teach from a browser (see the `marionette-web` crate).

use std::net::SocketAddr;
use std::path::PathBuf;

use anyhow::Result;
use clap::Args;

use crate::learn::{open_memory, LearnArgs};
use crate::session::LinkArgs;
use marionette_host::teach::{DeviceRobot, Recording, Start, TeachConfig, LIVE};
use marionette_web::{Outbox, PageWatch, WebConfig, WorkerConfig, DEFAULT_ADDR};

/// `marionette web`.
#[derive(Args)]
pub struct WebArgs {
    #[command(flatten)]
    link: LinkArgs,
    /// The memory: taught further when it exists, created when not. The journal is FILE.journal.
    #[arg(long)]
    memory: PathBuf,
    /// Append every demonstration, once judged, to this JSON Lines file (the form `eval` and `teach` read).
    #[arg(long)]
    record: Option<PathBuf>,
    /// The `subject` of the recorded demonstrations.
    #[arg(long, default_value = "web")]
    subject: String,
    /// Where to serve the page. Loopback by default; any other address needs this flag and then the token
    /// printed once in the URL.
    #[arg(long, default_value = DEFAULT_ADDR)]
    listen: SocketAddr,
    /// Go on with an interrupted session (the page, the server or the device was stopped).
    #[arg(long)]
    resume: bool,
    /// Seed of a new memory's learner.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// hil-sim's camera socket: every new concept gets a motor program by babbling (Figure 3, line 27).
    #[arg(long)]
    camera: Option<PathBuf>,
    /// How many times faster than real time the device's clock runs (`hil-sim --speed`; 1 for a board):
    /// performances and babbling wait that much less.
    #[arg(long, default_value_t = 1.0)]
    speed: f64,
    /// The memory rejects from now on (recorded in it, as `teach --reject`): the device answers "none of
    /// the concepts" where the best concept scores below its threshold, and the page then asks first
    /// whether the drawing is a new concept (No lets the robot guess). A memory that records it keeps
    /// rejecting without the flag.
    #[arg(long)]
    reject: bool,
    /// The device reports its guess every this many frames while a stroke is drawn (0: never).
    #[arg(long, default_value_t = 4)]
    report_every: u16,
    #[command(flatten)]
    learn: LearnArgs,
}

/// Serves the page and runs the session through it until Ctrl-C.
pub fn run_web(a: &WebArgs) -> Result<()> {
    anyhow::ensure!(
        !a.subject.trim().is_empty() && !a.subject.chars().any(char::is_control),
        "--subject must be a name on one line, got {:?}",
        a.subject
    );
    anyhow::ensure!(
        (1.0..=64.0).contains(&a.speed),
        "--speed {} must be from 1 to 64 (hil-sim's range)",
        a.speed
    );
    let (learner, _) = a.learn.configs()?;
    // The memory, its journal and the recording are updated in place: never one another, never through
    // a symbolic link, never a device node.
    let mut outputs = marionette_host::fsutil::Outputs::new("web", false);
    outputs.claim_in_place(&a.memory)?;
    outputs.claim_in_place(&marionette_host::teach::Journal::path_for(&a.memory))?;
    if let Some(r) = &a.record {
        outputs.claim_in_place(r)?;
    }
    let mut memory = open_memory(&a.memory, &learner, &a.learn.perception, a.seed)?;
    if a.reject {
        memory
            .reject
            .get_or_insert_with(marionette_host::learner::reject::RejectConfig::default);
    }
    let recording = a.record.as_deref().map(Recording::open).transpose()?;
    let mut robot = DeviceRobot::new(a.link.connect()?);
    robot.speed = a.speed;
    let outbox = Outbox::new();
    robot.watch = Some(std::sync::Arc::new(PageWatch::new(outbox.clone())));
    if let Some(c) = &a.camera {
        robot.camera = Some(marionette_host::motor::camera::CameraClient::connect(
            &c.to_string_lossy(),
        )?);
    }
    let started = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let cfg = WebConfig {
        listen: a.listen,
        link: robot.client.describe(),
        worker: WorkerConfig {
            subject: a.subject.trim().to_string(),
            report_every: a.report_every,
            started,
        },
        camera: a.camera.is_some(),
    };
    let teach = TeachConfig {
        data_name: LIVE.to_string(),
        memory_path: a.memory.clone(),
        start: if a.resume {
            Start::Resume
        } else {
            Start::Fresh
        },
        verbose: true,
    };
    marionette_web::serve(&cfg, teach, memory, robot, recording, outbox, |url| {
        println!("marionette web: open {url} (Ctrl-C stops; --resume goes on)");
    })?;
    Ok(())
}
