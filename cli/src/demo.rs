//! `demo`, the main job (see `marionette_host::teach::demo`).

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;

use marionette_host::data;
use marionette_host::fsutil::Outputs;
use marionette_host::teach::demo::{self, DemoConfig};
use marionette_link::hil_sim;

/// `marionette demo`.
#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Demonstrations (default: the bundled $1 sample, data/dollar1/relational.jsonl).
    #[arg(long, default_value = "data/dollar1/relational.jsonl")]
    data: PathBuf,
    /// Folder for the memory, its journal, the folds and the report. A second run replaces only what an
    /// earlier `demo` wrote there and is unchanged since (the folder's .marionette-outputs.json lists it):
    /// a memory taught further by hand, or any file of the user's, is left alone and the run refused.
    #[arg(long, default_value = "out/demo")]
    out: PathBuf,
    /// Replace files in --out that are not demo's own earlier outputs, and symbolic links (never their
    /// targets, never the data, never a device node).
    #[arg(long)]
    force: bool,
    /// Folds of the split (as `eval` and `split` make them).
    #[arg(long, default_value_t = 5)]
    folds: usize,
    /// The held-out fold.
    #[arg(long, default_value_t = 0)]
    fold: usize,
    /// Seed of the folds, the presentation order and the learner.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Teach and recall over CAN (the emulated SLCAN adapter) instead of the serial link.
    #[arg(long)]
    can: bool,
    /// The hil-sim program (default: $MARIONETTE_HIL_SIM, else beside this program).
    #[arg(long)]
    hil_sim: Option<PathBuf>,
}

/// Runs the main job and prints its headline figures.
pub fn run_demo(a: &DemoArgs) -> Result<()> {
    anyhow::ensure!(
        a.fold < a.folds && a.folds >= 2,
        "--fold {} must be below --folds {} (at least 2)",
        a.fold,
        a.folds
    );
    let demos = data::load(&a.data)?;
    // Before the work: every file the run replaces must be its own.
    let mut outputs = Outputs::new("demo", a.force);
    outputs.input(&a.data)?;
    for name in demo::OUTPUT_FILES {
        outputs.claim(&a.out.join(name))?;
    }
    let hil_sim = match &a.hil_sim {
        Some(p) => p.clone(),
        None => hil_sim::binary().context("pass --hil-sim PATH")?,
    };
    let cfg = DemoConfig {
        dataset: a.data.display().to_string(),
        out: a.out.clone(),
        folds: a.folds,
        fold: a.fold,
        seed: a.seed,
        can: a.can,
        hil_sim,
    };
    let out = demo::run(&cfg, &demos)?;
    out.write(&a.out)?;
    outputs.record()?;
    println!(
        "device recall {:.2} % of {} held-out demos (host {:.2} %, agreement {:.2} %); {} concepts, WM {}, LTM {}; report: {}",
        100.0 * out.recall.accuracy,
        out.recall.demos,
        100.0 * out.host_accuracy,
        100.0 * out.device_host_agreement,
        out.concepts,
        out.wm_size,
        out.ltm_size,
        a.out.join("report.md").display()
    );
    Ok(())
}
