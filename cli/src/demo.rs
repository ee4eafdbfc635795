//! `demo`, the main job (see `marionette_host::teach::demo`): one progress bar per phase, then a short
//! summary.

use std::path::PathBuf;

use crate::bar::Bar;
use anyhow::{Context, Result};
use clap::Args;

use marionette_host::data;
use marionette_host::fsutil::Outputs;
use marionette_host::motor::perform::PlanConfig;
use marionette_host::progress::Progress;
use marionette_host::teach::demo::{self, DemoConfig, MotorPhases, Phases};
use marionette_link::hil_sim;

/// `marionette demo`.
#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Demonstrations (default: the bundled $1 sample, data/dollar1/relational.jsonl).
    #[arg(long, default_value = "data/dollar1/relational.jsonl")]
    data: PathBuf,
    /// Folder for the memory, its journal, the folds, hil-sim's links and the report. A second run
    /// replaces only what an earlier `demo` wrote there and is unchanged since (the folder's
    /// .marionette-outputs.json lists it): a memory taught further by hand, or any file of the user's, is
    /// left alone and the run refused.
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
    /// Seed of babbling's perturbations and of the inverse model's weights.
    #[arg(long, default_value_t = 11)]
    motor_seed: u64,
    /// Teach and recall over CAN (the emulated SLCAN adapter) instead of the serial link.
    #[arg(long)]
    can: bool,
    /// hil-sim's clock runs this many times faster than real time (babbling and performing wait on it),
    /// 1 to 64. Device time waits for a host the machine is slow to schedule (hil-sim
    /// --wait-for-host-ms), so the host is not late at any speed; 32 makes the robot's time a small part
    /// of the run (the host's own work is the rest) while the camera frames' delay on a busy machine,
    /// which costs the babbling's alignment that delay times the speed, stays a few milliseconds of
    /// device time.
    #[arg(long, default_value_t = 32.0)]
    speed: f64,
    /// For CI: babble and perform two concepts only, with 12 goals and one practice round.
    #[arg(long)]
    quick: bool,
    /// Say what happens with every demo, not only the bars and the summary.
    #[arg(long)]
    verbose: bool,
    /// The hil-sim program (default: $MARIONETTE_HIL_SIM, else beside this program).
    #[arg(long)]
    hil_sim: Option<PathBuf>,
}

/// One bar per phase, left on the screen when the phase ends.
struct PhaseBars;

impl Phases for PhaseBars {
    fn phase(&self, name: &'static str) -> Box<dyn Progress + '_> {
        let unit = match name {
            "teach" | "recall" => "demos",
            _ => "concepts",
        };
        Box::new(Bar::kept(&format!(
            "{name:>8} [{{bar:40}}] {{pos}}/{{len}} {unit} {{elapsed:>4}} {{msg}}"
        )))
    }
}

/// Runs the main job and prints its headline figures.
pub fn run_demo(a: &DemoArgs) -> Result<()> {
    anyhow::ensure!(
        a.fold < a.folds && a.folds >= 2,
        "--fold {} must be below --folds {} (at least 2)",
        a.fold,
        a.folds
    );
    anyhow::ensure!(
        (1.0..=64.0).contains(&a.speed),
        "--speed {} must be from 1 to 64 (hil-sim's range)",
        a.speed
    );
    let demos = data::load(&a.data)?;
    // Before the work: every file the run replaces must be its own.
    let mut outputs = Outputs::new("demo", a.force);
    outputs.input(&a.data)?;
    // The pictures of every concept the data may teach, too (an earlier run's are replaced).
    let mut names: Vec<String> = demo::OUTPUT_FILES.iter().map(|f| f.to_string()).collect();
    for d in &demos {
        names.extend(demo::concept_files(&d.concept));
    }
    let mut seen = std::collections::HashSet::new();
    for name in names {
        if seen.insert(name.clone()) {
            outputs.claim(&a.out.join(name))?;
        }
    }
    let hil_sim = match &a.hil_sim {
        Some(p) => p.clone(),
        None => hil_sim::binary().context("pass --hil-sim PATH")?,
    };
    let mut plan = PlanConfig::default();
    plan.babble.seed = a.motor_seed;
    plan.train.seed = a.motor_seed;
    if a.quick {
        plan.goals = 12;
        plan.rehearsals = 1;
    }
    let cfg = DemoConfig {
        dataset: a.data.display().to_string(),
        out: a.out.clone(),
        folds: a.folds,
        fold: a.fold,
        seed: a.seed,
        can: a.can,
        hil_sim,
        motor: MotorPhases {
            plan,
            concepts: a.quick.then_some(2),
            speed: a.speed,
        },
        verbose: a.verbose,
    };
    let out = demo::run(&cfg, &demos, &PhaseBars)?;
    out.write(&a.out)?;
    outputs.record()?;
    println!(
        "device recall {:.2} % of {} held-out demos (host {:.2} %, agreement {:.2} %); {} concepts, WM {}, LTM {}",
        100.0 * out.recall.accuracy,
        out.recall.demos,
        100.0 * out.host_accuracy,
        100.0 * out.device_host_agreement,
        out.concepts,
        out.wm_size,
        out.ltm_size,
    );
    let worst = out
        .performances
        .iter()
        .map(|p| p.rms_error_fraction)
        .fold(0.0, f64::max);
    println!(
        "performed {} concepts: {} recognised by the device as themselves, rms_error_fraction at most {:.3}, {:.0} s of robot time babbling and practising",
        out.performances.len(),
        out.performances_recognised,
        worst,
        out.robot_seconds
    );
    println!(
        "{:.0} s in all; report: {}",
        out.elapsed_seconds,
        a.out.join("report.md").display()
    );
    Ok(())
}
