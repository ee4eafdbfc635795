//! `marionette babble` and `marionette perform`: the motor system against the device and its camera.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::Args;

use crate::session::LinkArgs;
use marionette_host::fsutil::{self, Outputs};
use marionette_host::learner::{ConceptId, Learner, Memory};
use marionette_host::motor::babble::observe;
use marionette_host::motor::camera::CameraClient;
use marionette_host::motor::device_body::DeviceBody;
use marionette_host::motor::perform::{
    concept_hmm, learn_program, paths_svg, perceive, perform, recognised_by, PlanConfig, Start,
};
use marionette_host::motor::CHANNELS;

/// `marionette babble`.
#[derive(Args, Debug)]
pub struct BabbleArgs {
    #[command(flatten)]
    link: LinkArgs,
    /// The camera's socket (hil-sim --camera PATH).
    #[arg(long)]
    camera: String,
    /// The memory file: its concepts are babbled for, their programs saved into it.
    #[arg(long)]
    memory: PathBuf,
    /// Only this concept (default: every concept without a motor program yet).
    #[arg(long)]
    concept: Option<String>,
    /// Seed of the perturbations and of the inverse model's weights.
    #[arg(long, default_value_t = 11)]
    seed: u64,
    /// Temporary goals along the path (fewer: a coarser inverse model, quicker babbling).
    #[arg(long, default_value_t = PlanConfig::default().goals)]
    goals: usize,
    /// Practice rounds after babbling, at most (each plays the program and re-aims it; 0: none); practice
    /// stops once a play is recognised as the concept and close to its target.
    #[arg(long, default_value_t = PlanConfig::default().rehearsals)]
    rehearsals: usize,
    /// The device's clock runs this many times faster than real time (`hil-sim --speed`).
    #[arg(long, default_value_t = 1.0)]
    speed: f64,
    /// Babble each concept from nothing instead of from the memory's body model (every pose tried for
    /// any concept); the body model is then left as it is.
    #[arg(long)]
    per_concept: bool,
}

/// `marionette perform`.
#[derive(Args, Debug)]
pub struct PerformArgs {
    #[command(flatten)]
    link: LinkArgs,
    /// The camera's socket (hil-sim --camera PATH).
    #[arg(long)]
    camera: String,
    /// The memory file (with the concept's motor program, from `babble`).
    #[arg(long)]
    memory: PathBuf,
    /// The concept to perform.
    #[arg(long)]
    concept: String,
    /// Write the target against the performed path here (default: perform-CONCEPT.svg). An existing file
    /// is replaced only when an earlier `perform` wrote it and it is unchanged since.
    #[arg(long)]
    svg: Option<PathBuf>,
    /// Replace an existing picture that is not perform's own earlier output, or a symbolic link (never its
    /// target, never the memory, never a device node).
    #[arg(long)]
    force: bool,
    /// Print one JSON object: {"concept", "rms_error_fraction", "recognized_as", ...}.
    #[arg(long)]
    json: bool,
    /// The device's clock runs this many times faster than real time (`hil-sim --speed`).
    #[arg(long, default_value_t = 1.0)]
    speed: f64,
}

fn concept_id(memory: &Memory, name: &str, file: &std::path::Path) -> Result<ConceptId> {
    memory
        .concepts
        .iter()
        .find(|c| c.name == name)
        .map(|c| c.id)
        .with_context(|| format!("{}: no concept named {name:?}", file.display()))
}

/// Babbles for the chosen concepts and saves their programs into the memory.
pub fn run_babble(a: &BabbleArgs) -> Result<()> {
    // The memory is updated in place: never through a symbolic link, never a device node.
    Outputs::new("babble", false).claim_in_place(&a.memory)?;
    let mut memory = Memory::load(&a.memory)?;
    let ids: Vec<ConceptId> = match &a.concept {
        Some(name) => vec![concept_id(&memory, name, &a.memory)?],
        None => memory
            .concepts
            .iter()
            .filter(|c| memory.motor.program(c.id).is_none())
            .map(|c| c.id)
            .collect(),
    };
    let mut client = a.link.connect()?;
    let camera = CameraClient::connect(&a.camera)?;
    let mut body = DeviceBody::new(&mut client, &camera, a.speed);
    let mut cfg = PlanConfig::default();
    cfg.babble.seed = a.seed;
    cfg.train.seed = a.seed;
    cfg.goals = a.goals.max(2);
    cfg.rehearsals = a.rehearsals;
    if a.per_concept {
        cfg.body = marionette_host::motor::perform::BodyMode::PerConcept;
    }
    let rest = [1500; CHANNELS];
    for id in ids {
        let name = memory
            .concept(id)
            .map(|c| c.name.clone())
            .unwrap_or_default();
        let Some(hmm) = concept_hmm(&memory, id).cloned() else {
            eprintln!("{name}: no model to babble for, skipped");
            continue;
        };
        let wall = Instant::now();
        let centre = observe(&mut body, rest, cfg.babble.rate_hz)?;
        let mut known = std::mem::take(&mut memory.motor.body);
        let learner = Learner {
            memory: memory.clone(),
        };
        let learned = learn_program(
            &mut body,
            id,
            &hmm,
            Start {
                pose: rest,
                seen: centre,
            },
            &mut known,
            &cfg,
            &recognised_by(&learner, id),
        );
        memory.motor.body = known;
        let (program, report) = learned?;
        println!(
            "{name}: {} goals known, {} probes; babbling {} perturbation steps in {} batches, {}/{} goals within {} px, {:.0} s of playing; {} practice rounds {:.0} s; {:.1} s in all; program {} keyframes in {:.1} s",
            report.known_goals,
            report.probes,
            report.steps,
            report.batches,
            report.reached,
            report.goal_errors.len(),
            cfg.babble.tolerance_px,
            report.body_seconds,
            report.practice_rounds,
            report.rehearsal_seconds,
            wall.elapsed().as_secs_f64(),
            program.keyframes.len(),
            program.duration().as_secs_f64()
        );
        memory.motor.set(program);
        // Saved after each concept: an interrupted run keeps what it learned.
        memory.save(&a.memory)?;
    }
    Ok(())
}

/// Performs a concept, measures it, and says what the learner recognises in it.
pub fn run_perform(a: &PerformArgs) -> Result<()> {
    let svg = a
        .svg
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("perform-{}.svg", a.concept)));
    let mut outputs = Outputs::new("perform", a.force);
    outputs.input(&a.memory)?;
    outputs.claim(&svg)?;
    let memory = Memory::load(&a.memory)?;
    let id = concept_id(&memory, &a.concept, &a.memory)?;
    let Some(program) = memory.motor.program(id).cloned() else {
        bail!(
            "{}: concept {:?} has no motor program; run `marionette babble` first",
            a.memory.display(),
            a.concept
        );
    };
    let hmm = concept_hmm(&memory, id).cloned().with_context(|| {
        format!(
            "{}: concept {:?} has no model",
            a.memory.display(),
            a.concept
        )
    })?;
    let mut client = a.link.connect()?;
    let camera = CameraClient::connect(&a.camera)?;
    let mut body = DeviceBody::new(&mut client, &camera, a.speed);
    let p = perform(&mut body, &program, &hmm)?;
    let learner = Learner { memory };
    let recognized = learner
        .recall(&perceive(&p.performed, &learner.memory.features))
        .and_then(|r| learner.memory.concept(r.concept))
        .map(|c| c.name.clone());
    fsutil::write_atomic(
        &svg,
        paths_svg(&a.concept, &p.target, &p.performed).as_bytes(),
    )
    .with_context(|| format!("writing {}", svg.display()))?;
    outputs.record()?;
    if a.json {
        let out = serde_json::json!({
            "concept": a.concept,
            "rms_error_fraction": p.rms_error_fraction,
            "recognized_as": recognized,
            "lag_ms": p.lag_ms,
            "svg": svg,
        });
        println!("{out}");
    } else {
        println!(
            "{}: rms_error_fraction {:.3}, recognised as {}, picture {}",
            a.concept,
            p.rms_error_fraction,
            recognized.as_deref().unwrap_or("nothing"),
            svg.display()
        );
    }
    Ok(())
}
