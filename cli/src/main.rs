//! `marionette`: teach a robot concepts by imitation. The command line only: each subcommand's arguments
//! (clap) are checked into the library's configs, the library computes, and these files print and draw
//! progress bars. `main` → [`run`] → [`ExitCode`].
//!
//! Exit codes: 0 success, 1 failure (the message names the file, port or demo at fault, and its causes),
//! 2 bad arguments.

mod bar;
mod demo;
mod eval;
mod keys;
mod learn;
mod motor;
mod session;
mod video;
mod web;

use std::process::ExitCode;

use anyhow::Result;
use clap::{Args, Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "marionette",
    version,
    about = "Teach a string-puppet robot concepts by imitation (ACML 2010)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Cross-validate the concept learner on a data set and write a report with the paper's tables and figures.
    Eval(eval::EvalArgs),
    /// Write the training and test demos of one fold, exactly as `eval` makes them.
    Split(eval::SplitArgs),
    /// Track the hand in a video (Y4M or a folder of PNG frames) and write its trajectory as demonstration(s).
    Track(video::TrackArgs),
    /// Render a test video of demo(s) over clutter, with the true hand path beside it.
    RenderVideo(video::RenderArgs),
    /// Write a new random device key to a file (mode 0600; never overwrites).
    Keygen(keys::KeygenArgs),
    /// Give a device in its provisioning state its key (once; it then takes only requests signed with it).
    Provision(keys::ProvisionArgs),
    /// Show the device's versions, capacities and active tables.
    Info(session::InfoArgs),
    /// Send a saved memory's models to the device (verified; on failure it keeps its previous tables).
    Push(session::PushArgs),
    /// Stop all motion at once.
    Stop(session::StopArgs),
    /// Teach the device demonstrations with a teacher who says yes or no (journaled; resumable).
    Teach(TeachCmd),
    /// Have the device recognise demonstrations on its own; report accuracy and confusion.
    Recall(RecallCmd),
    /// The main job: start hil-sim, teach it a fold of the bundled sample, recall the rest through it.
    Demo(demo::DemoArgs),
    /// Motor babbling for a memory's concepts (camera goals on their paths); saves their motor programs.
    Babble(motor::BabbleArgs),
    /// Perform a concept open loop, record it with the camera, compare with its target, recognise it.
    Perform(motor::PerformArgs),
    /// Teach from a browser: serve a local page where a person draws, the robot guesses and performs, the person says yes or no.
    Web(Box<web::WebArgs>),
}

#[derive(Args)]
struct TeachCmd {
    #[command(flatten)]
    session: session::TeachArgs,
    #[command(flatten)]
    learn: learn::LearnArgs,
}

#[derive(Args)]
struct RecallCmd {
    #[command(flatten)]
    recall: session::RecallArgs,
    /// The perception of the memory the device was taught: --memory FILE's own; without --memory, the
    /// default rules' unless these say otherwise (a memory taught with --rules paper: give --memory, or
    /// --scale-to 0).
    #[command(flatten)]
    perception: learn::PerceptionArgs,
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // The error and every cause, outermost first.
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Runs one subcommand.
fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Eval(a) => eval::run_eval(a),
        Command::Split(a) => eval::run_split(a),
        Command::Track(a) => video::run_track(&a),
        Command::RenderVideo(a) => video::run_render(&a),
        Command::Keygen(a) => keys::run_keygen(&a),
        Command::Provision(a) => keys::run_provision(&a),
        Command::Info(a) => session::run_info(&a),
        Command::Push(a) => session::run_push(&a),
        Command::Stop(a) => session::run_stop(&a),
        Command::Teach(a) => {
            let (learner, _) = a.learn.configs()?;
            session::run_teach(&a.session, &learner, &a.learn.perception)
        }
        Command::Recall(a) => session::run_recall(&a.recall, &a.perception),
        Command::Demo(a) => demo::run_demo(&a),
        Command::Babble(a) => motor::run_babble(&a),
        Command::Perform(a) => motor::run_perform(&a),
        Command::Web(a) => web::run_web(&a),
    }
}
