//! `eval` and `split`.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, ValueEnum};

use crate::bar::Bar;
use crate::learn::LearnArgs;
use marionette_host::data;
use marionette_host::eval::{self, EvalConfig};
use marionette_host::fsutil::Outputs;

#[derive(Clone, Copy, PartialEq, ValueEnum)]
enum ProtocolArg {
    /// Stratified k-fold cross-validation (`--folds`), the paper's.
    KFold,
    /// The $1 study's: per subject and drawing speed, k demos of every label taught, one other recalled.
    UserDependent,
    /// Leave one subject out.
    UserIndependent,
}

#[derive(Args)]
pub struct EvalArgs {
    /// A JSON Lines file of demonstrations, or a folder of $1 XML logs.
    #[arg(long)]
    data: PathBuf,
    /// How demos are split into what is taught and what is recalled.
    #[arg(long, value_enum, default_value_t = ProtocolArg::KFold)]
    protocol: ProtocolArg,
    /// Number of cross-validation folds (k-fold).
    #[arg(long, default_value_t = 5)]
    folds: usize,
    /// Training demos per label, one point of the learning curve each (user-dependent).
    #[arg(long, value_delimiter = ',', default_value = "1,2,3,5,9")]
    per_class: Vec<usize>,
    /// Random draws per subject, speed and k (user-dependent).
    #[arg(long, default_value_t = 10)]
    repeats: usize,
    /// One group per subject, speeds pooled (user-dependent).
    #[arg(long)]
    pool_speeds: bool,
    /// Seed of folds, presentation orders and learning.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Folder for report.json, report.md and the SVG figures. Files there that an earlier `eval` did not
    /// write (or that changed since) are never replaced, unless --force.
    #[arg(long, default_value = "out/eval")]
    out: PathBuf,
    /// Replace existing files that are not eval's own earlier outputs, and symbolic links (never their
    /// targets, never an input or a device node).
    #[arg(long)]
    force: bool,
    /// Presentation orders over which to report accuracy's spread.
    #[arg(long, default_value_t = 1)]
    orders: usize,
    /// Also run with a teacher who errs with this probability.
    #[arg(long)]
    teacher_error: Option<f64>,
    /// Skip the batch-HMM and DTW baselines.
    #[arg(long)]
    no_baselines: bool,
    /// Open set: leave this many concepts (drawn with the seed) out of training and offer their demos at
    /// test time; the report gains the rejection figures (`open_set`) and `open_set.svg`.
    #[arg(long, default_value_t = 0)]
    unseen_concepts: usize,
    /// Worker threads over folds (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    #[command(flatten)]
    learn: LearnArgs,
}

#[derive(Args)]
pub struct SplitArgs {
    /// A JSON Lines file of demonstrations, or a folder of $1 XML logs.
    #[arg(long)]
    data: PathBuf,
    /// Number of folds.
    #[arg(long, default_value_t = 5)]
    folds: usize,
    /// Which fold is the test fold (0-based).
    #[arg(long)]
    fold: usize,
    /// The seed given to `eval`.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Where to write the training demos (JSON Lines, in eval's presentation order).
    #[arg(long)]
    train: PathBuf,
    /// Where to write the test demos (JSON Lines).
    #[arg(long)]
    test: PathBuf,
    /// Replace existing files that are not split's own earlier outputs, and symbolic links (never their
    /// targets, never an input or a device node). Without it, only files an earlier `split` wrote and that
    /// are unchanged since are replaced (the folder's .marionette-outputs.json lists them).
    #[arg(long)]
    force: bool,
}

/// Runs `eval`: cross-validates, writes the report and its figures, prints the headline figures.
pub fn run_eval(a: EvalArgs) -> Result<()> {
    let demos = data::load(&a.data)?;
    let (learner, features) = a.learn.configs()?;
    features.check(&a.data, &demos)?;
    if let Some(p) = a.teacher_error {
        anyhow::ensure!(
            (0.0..=1.0).contains(&p),
            "--teacher-error must be a probability in [0, 1], got {p}"
        );
    }
    // Before the work: an --out that cannot be a folder, or holds files that are not eval's own, fails
    // now, not after the evaluation.
    eval::prepare_dir(&a.out)?;
    let mut outputs = Outputs::new("eval", a.force);
    outputs.input(&a.data)?;
    let owned = |files: &[&str]| files.iter().map(|f| f.to_string()).collect::<Vec<_>>();
    let files = match a.protocol {
        ProtocolArg::KFold => owned(&eval::REPORT_FILES),
        ProtocolArg::UserDependent => eval::curve_files(&a.per_class),
        ProtocolArg::UserIndependent => owned(&eval::subject_report::SubjectsReport::FILES),
    };
    for name in &files {
        outputs.claim(&a.out.join(name))?;
    }
    let threads = a
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let cfg = EvalConfig {
        folds: a.folds,
        seed: a.seed,
        learner,
        features,
        orders: a.orders.max(1),
        teacher_error: a.teacher_error,
        baselines: !a.no_baselines,
        threads,
        unseen_concepts: a.unseen_concepts,
    };
    let bar = Bar::new(
        "{spinner} {msg} [{bar:40}] {pos}/{len} demos ({eta} left)",
        &format!("eval {}", a.data.display()),
    );
    let dataset = a.data.display().to_string();
    match a.protocol {
        ProtocolArg::KFold => {}
        ProtocolArg::UserDependent => {
            let ud = eval::protocols::UserDependent {
                per_class: a.per_class.clone(),
                repeats: a.repeats,
                pool_speeds: a.pool_speeds,
            };
            let started = std::time::Instant::now();
            let runs = eval::protocols::user_dependent(&demos, &cfg, &ud, &bar)?;
            let ctx = eval::curve::CurveContext {
                dataset: &dataset,
                demos: demos.len(),
                seed: cfg.seed,
                protocol: &ud,
                learner: &cfg.learner,
                features: &cfg.features,
                elapsed_seconds: started.elapsed().as_secs_f64(),
                unseen: &eval::open_set::draw_unseen(&demos, cfg.unseen_concepts, cfg.seed)?,
            };
            let report = eval::curve::CurveReport::new(&ctx, &runs);
            drop(bar);
            report.write(&a.out)?;
            outputs.record()?;
            for p in &report.per_class {
                let b = p.baselines.as_ref().map_or(String::new(), |b| {
                    format!(
                        "; batch HMM {:.2} %, DTW 1-NN {:.2} %, $1 {:.2} %",
                        100.0 * b.batch_hmm.accuracy.mean,
                        100.0 * b.dtw_1nn.accuracy.mean,
                        100.0 * b.dollar1.accuracy.mean
                    )
                });
                println!(
                    "k = {}: accuracy {:.2} % (std {:.2}) over {} runs; punishments/demo {:.3} (known concepts: {:.3} then {:.3}); WM {:.1}, LTM {:.1}{b}",
                    p.k,
                    100.0 * p.accuracy.mean,
                    100.0 * p.accuracy.std,
                    p.runs,
                    p.punishments_per_demo,
                    p.punishments_known.first_half,
                    p.punishments_known.second_half,
                    p.wm_size.mean,
                    p.ltm_size.mean
                );
                if let Some(o) = &p.open_set {
                    println!(
                        "  open set ({} unseen: {}): unseen demos rejected {:.2} %, taught falsely rejected {:.2} %, taught accuracy {:.2} %",
                        o.unseen_concepts.len(),
                        o.unseen_concepts.join(", "),
                        100.0 * o.unseen_rejected,
                        100.0 * o.taught_rejected,
                        100.0 * o.taught_accuracy
                    );
                }
            }
            println!(
                "{:.1} s; report: {}",
                report.elapsed_seconds,
                a.out.join("report.md").display()
            );
            return Ok(());
        }
        ProtocolArg::UserIndependent => {
            anyhow::ensure!(
                a.unseen_concepts == 0,
                "--unseen-concepts works with --protocol k-fold and user-dependent, not user-independent"
            );
            let started = std::time::Instant::now();
            let runs = eval::protocols::user_independent(&demos, &cfg, &bar)?;
            let report = eval::subject_report::SubjectsReport::new(
                &dataset,
                cfg.seed,
                &cfg.learner,
                &cfg.features,
                &runs,
                started.elapsed().as_secs_f64(),
            );
            drop(bar);
            report.write(&a.out)?;
            outputs.record()?;
            print!("{}", report.markdown());
            return Ok(());
        }
    }
    let report = eval::evaluate(&dataset, &demos, &cfg, &bar)?;
    drop(bar);
    eval::write_report(&report, &a.out)?;
    outputs.record()?;
    println!(
        "accuracy {:.2} % (std {:.2}) over {} folds of {} demos; WM {:.1}, LTM {:.1}; {:.1} s",
        100.0 * report.accuracy.mean,
        100.0 * report.accuracy.std,
        report.folds,
        report.demos,
        report.wm_size.mean,
        report.ltm_size.mean,
        report.elapsed_seconds
    );
    if let Some(o) = &report.open_set {
        println!(
            "open set ({} unseen: {}): unseen demos rejected {:.2} %, taught falsely rejected {:.2} %, taught accuracy {:.2} %",
            o.unseen_concepts.len(),
            o.unseen_concepts.join(", "),
            100.0 * o.unseen_rejected,
            100.0 * o.taught_rejected,
            100.0 * o.taught_accuracy
        );
    }
    if let Some(b) = &report.baselines {
        println!(
            "baselines told the labels: batch HMM {:.2} %, DTW 1-NN {:.2} %",
            100.0 * b.batch_hmm.accuracy.mean,
            100.0 * b.dtw_1nn.accuracy.mean
        );
    }
    println!("report: {}", a.out.join("report.md").display());
    Ok(())
}

/// Runs `split`: writes one fold's training and test demos.
pub fn run_split(a: SplitArgs) -> Result<()> {
    let demos = data::load(&a.data)?;
    anyhow::ensure!(
        a.folds >= 2 && a.folds <= demos.len(),
        "cannot make {} folds of {} demos in {}",
        a.folds,
        demos.len(),
        a.data.display()
    );
    anyhow::ensure!(
        a.fold < a.folds,
        "--fold {} is not below --folds {}",
        a.fold,
        a.folds
    );
    let mut outputs = Outputs::new("split", a.force);
    outputs.input(&a.data)?;
    outputs.claim(&a.train)?;
    outputs.claim(&a.test)?;
    let (train, test) = eval::folds::split(
        &demos,
        a.folds,
        a.fold,
        a.seed,
        eval::order_seed(a.seed, a.fold, 0),
    );
    data::jsonl::save(&a.train, &train).with_context(|| "writing the training fold")?;
    data::jsonl::save(&a.test, &test).with_context(|| "writing the test fold")?;
    outputs.record()?;
    eprintln!(
        "fold {} of {}: {} training and {} test demos; `marionette teach --seed {}` learns as `eval` does on this fold",
        a.fold,
        a.folds,
        train.len(),
        test.len(),
        eval::learner_seed(a.seed, a.fold, 0)
    );
    Ok(())
}
