//! Evaluation as in section 5.2: k-fold cross-validation, learning incrementally on the training folds
//! with the oracle teacher in a seeded random order, recall on the test fold without it; baselines that
//! know the labels on the same folds; reports with the paper's tables and figures.

pub mod baselines;
pub mod curve;
pub mod curve_plots;
pub mod dollar1;
pub mod folds;
pub mod mds;
pub mod open_set;
pub mod plots;
pub mod protocols;
pub mod report;
pub mod subject_report;
mod write;

use std::collections::BTreeMap;

use crate::data::{Demo, FeatureConfig};
use crate::hmm::{GaussianHmm, HmmError, Sequence};
use crate::learner::reject::{self, RejectConfig, Thresholds};
use crate::learner::{Learner, LearnerConfig, ModelKind, NoisyTeacher, OracleTeacher};
use crate::progress::Progress;
pub use write::{
    curve_files, open_set_curve_file, prepare_dir, write_report, WriteError, CURVE_FILES,
    REPORT_FILES,
};

/// What an evaluation runs.
#[derive(Clone, Debug)]
pub struct EvalConfig {
    /// Number of folds.
    pub folds: usize,
    /// Seed of the folds, the presentation orders and the learner.
    pub seed: u64,
    /// The learner.
    pub learner: LearnerConfig,
    /// Perception.
    pub features: FeatureConfig,
    /// Presentation orders over which accuracy's spread is reported (1 = the main run only).
    pub orders: usize,
    /// Also run with a teacher who errs with this probability.
    pub teacher_error: Option<f64>,
    /// Run the batch-HMM and DTW baselines.
    pub baselines: bool,
    /// Worker threads over folds.
    pub threads: usize,
    /// Concepts left out of training and offered at test time (0: every concept is taught); see
    /// [`open_set`].
    pub unseen_concepts: usize,
}

/// Everything measured on one fold.
#[derive(Clone, Debug)]
pub struct FoldResult {
    /// Fold index.
    pub fold: usize,
    /// Fraction of test demos recalled as their concept.
    pub accuracy: f64,
    /// WM exemplars at the end of learning.
    pub wm_size: usize,
    /// LTM prototypes at the end of learning.
    pub ltm_size: usize,
    /// LTM prototypes per concept (named by the teacher).
    pub prototypes_per_concept: BTreeMap<String, usize>,
    /// Counts: rows true concept, columns recognised, over the dataset's concepts (sorted).
    pub confusion: Vec<Vec<usize>>,
    /// Test demos of each concept (a row's total, including demos recognised as nothing).
    pub test_per_concept: Vec<usize>,
    /// Concepts the learner made.
    pub concepts: usize,
    /// The teacher's first reinforcement per training demo.
    pub first_reinforcement: Vec<i8>,
    /// Punishments per training demo.
    pub punishments_per_demo: f64,
    /// WM and LTM size after each training demo.
    pub wm_trace: Vec<usize>,
    /// See `wm_trace`.
    pub ltm_trace: Vec<usize>,
    /// The LTM prototypes with their concept names (for the proto-symbol space).
    pub prototypes: Vec<(String, GaussianHmm)>,
    /// Accuracy of the batch HMM classifier told the labels.
    pub batch_hmm: Option<f64>,
    /// Accuracy of DTW 1-nearest-neighbour told the labels.
    pub dtw_1nn: Option<f64>,
    /// With unseen concepts: every test demo's outcome under rejection.
    pub open_set: Vec<open_set::Sample>,
}

/// The seed of presentation order `order` of fold `fold`.
pub fn order_seed(seed: u64, fold: usize, order: usize) -> u64 {
    seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ ((fold as u64) << 32) ^ order as u64
}

/// The seed of the learner of presentation order `order` of fold `fold` (what `teach --seed` takes to
/// reproduce that fold of `eval`).
pub fn learner_seed(seed: u64, fold: usize, order: usize) -> u64 {
    order_seed(seed, fold, order) ^ 0x5EED
}

/// The dataset's concepts, sorted: the confusion matrix's rows and columns.
pub fn concept_names(demos: &[Demo]) -> Vec<String> {
    let mut c: Vec<String> = demos.iter().map(|d| d.concept.clone()).collect();
    c.sort();
    c.dedup();
    c
}

/// Learns on fold `fold`'s training demos and recalls its test demos.
pub fn run_fold(
    demos: &[Demo],
    cfg: &EvalConfig,
    fold: usize,
    order: usize,
    teacher_error: f64,
    progress: &dyn Progress,
) -> Result<FoldResult, EvalError> {
    let concepts = concept_names(demos);
    let unseen = open_set::draw_unseen(demos, cfg.unseen_concepts, cfg.seed)?;
    let (train, test) = folds::split(
        demos,
        cfg.folds,
        fold,
        cfg.seed,
        order_seed(cfg.seed, fold, order),
    );
    // Unseen concepts are never taught; their test demos stay in the test fold.
    let train: Vec<Demo> = train
        .into_iter()
        .filter(|d| !unseen.contains(&d.concept))
        .collect();
    let feats = |d: &Demo| cfg.features.extract(d);
    let mut learner = Learner::with_features(
        cfg.learner.clone(),
        cfg.features.clone(),
        order_seed(cfg.seed, fold, order) ^ 0x5EED,
    );
    let mut teacher = NoisyTeacher::new(
        OracleTeacher::new(),
        teacher_error,
        order_seed(cfg.seed, fold, order) ^ 0x7EAC,
    );
    let mut first = Vec::with_capacity(train.len());
    let (mut wm_trace, mut ltm_trace) = (Vec::new(), Vec::new());
    let mut punishments = 0;
    for d in &train {
        teacher.inner.present(&d.concept);
        let o = learner.observe(&feats(d), &mut teacher)?;
        first.push(o.first_reinforcement);
        punishments += o.punishments;
        wm_trace.push(learner.memory.wm_size());
        ltm_trace.push(learner.memory.ltm_size());
        progress.advance(1);
    }
    let mem = &learner.memory;
    let name_of = |id| mem.concept(id).map(|c| c.name.clone()).unwrap_or_default();
    let mut confusion = vec![vec![0; concepts.len()]; concepts.len()];
    let mut correct = 0;
    let mut test_per_concept = vec![0; concepts.len()];
    let mut taught_tests = 0;
    let mut samples = Vec::new();
    let thresholds =
        (!unseen.is_empty()).then(|| Thresholds::calibrate(mem, &RejectConfig::default()));
    for d in &test {
        let x = feats(d);
        let scores = learner.score(&x);
        let got = learner.recall_scored(&scores).map(|r| name_of(r.concept));
        let taught = !unseen.contains(&d.concept);
        taught_tests += usize::from(taught);
        if let Some(t) = &thresholds {
            let decision = reject::decide(mem, t, &scores, x.len());
            samples.push(open_set::Sample {
                taught,
                correct: decision.best.map(|(c, _)| name_of(c)).as_deref()
                    == Some(d.concept.as_str()),
                slack: decision.slack,
            });
        }
        let row = concepts
            .iter()
            .position(|c| *c == d.concept)
            .expect("test concept is listed");
        test_per_concept[row] += 1;
        if let Some(col) = got
            .as_ref()
            .and_then(|g| concepts.iter().position(|c| c == g))
        {
            confusion[row][col] += 1;
        }
        correct += usize::from(got.as_deref() == Some(d.concept.as_str()));
    }
    let mut prototypes_per_concept = BTreeMap::new();
    let mut prototypes = Vec::new();
    for m in mem.of_kind(ModelKind::Prototype) {
        *prototypes_per_concept
            .entry(name_of(m.concept))
            .or_insert(0) += 1;
        prototypes.push((name_of(m.concept), m.hmm.clone()));
    }
    let (batch_hmm, dtw_1nn) = if cfg.baselines && order == 0 && teacher_error == 0.0 {
        let labelled: Vec<(String, Sequence)> =
            train.iter().map(|d| (d.label.clone(), feats(d))).collect();
        let concept_of: BTreeMap<&str, &str> = train
            .iter()
            .map(|d| (d.label.as_str(), d.concept.as_str()))
            .collect();
        let batch = baselines::BatchHmm::fit(&cfg.learner.hmm, &labelled, cfg.seed ^ fold as u64)?;
        let (mut b_ok, mut d_ok) = (0, 0);
        for d in test.iter().filter(|d| !unseen.contains(&d.concept)) {
            let x = feats(d);
            b_ok += usize::from(concept_of[batch.predict(&x)] == d.concept);
            d_ok += usize::from(concept_of[baselines::dtw_1nn(&labelled, &x)] == d.concept);
        }
        (
            Some(b_ok as f64 / taught_tests.max(1) as f64),
            Some(d_ok as f64 / taught_tests.max(1) as f64),
        )
    } else {
        (None, None)
    };
    Ok(FoldResult {
        fold,
        // Of the taught concepts' demos (all of them without an open set).
        accuracy: correct as f64 / taught_tests.max(1) as f64,
        wm_size: mem.wm_size(),
        ltm_size: mem.ltm_size(),
        prototypes_per_concept,
        confusion,
        test_per_concept,
        concepts: mem.concepts.len(),
        first_reinforcement: first,
        punishments_per_demo: punishments as f64 / train.len().max(1) as f64,
        wm_trace,
        ltm_trace,
        prototypes,
        batch_hmm,
        dtw_1nn,
        open_set: samples,
    })
}

/// All folds of one presentation order, on `cfg.threads` threads; results in fold order.
pub fn cross_validate(
    demos: &[Demo],
    cfg: &EvalConfig,
    order: usize,
    teacher_error: f64,
    progress: &dyn Progress,
) -> Result<Vec<FoldResult>, EvalError> {
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results = std::sync::Mutex::new(Vec::new());
    std::thread::scope(|s| {
        for _ in 0..cfg.threads.max(1) {
            s.spawn(|| loop {
                let f = next.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                if f >= cfg.folds {
                    break;
                }
                let r = run_fold(demos, cfg, f, order, teacher_error, progress);
                results.lock().expect("no worker panicked").push((f, r));
            });
        }
    });
    let mut results = results.into_inner().expect("no worker panicked");
    results.sort_by_key(|(f, _)| *f);
    results.into_iter().map(|(_, r)| r).collect()
}

/// Runs the whole evaluation (main run, baselines, orders, erring teacher) and builds the report;
/// [`write_report`] writes it and its figures.
pub fn evaluate(
    dataset: &str,
    demos: &[Demo],
    cfg: &EvalConfig,
    progress: &dyn Progress,
) -> Result<report::Report, EvalError> {
    use report::*;
    if cfg.folds < 2 || cfg.folds > demos.len() {
        return Err(EvalError::Folds {
            folds: cfg.folds,
            demos: demos.len(),
        });
    }
    let started = std::time::Instant::now();
    let runs = 1 + cfg.orders.saturating_sub(1) + usize::from(cfg.teacher_error.is_some());
    let train_per_run = demos.len() * (cfg.folds - 1);
    progress.start((runs * train_per_run) as u64, 0);
    let main = cross_validate(demos, cfg, 0, 0.0, progress)?;
    let acc: Vec<f64> = main.iter().map(|f| f.accuracy).collect();
    let sizes = |f: fn(&FoldResult) -> usize| {
        MeanStd::of(&main.iter().map(|r| f(r) as f64).collect::<Vec<_>>())
    };
    let baselines = cfg.baselines.then(|| {
        let of = |f: fn(&FoldResult) -> Option<f64>| Baseline {
            accuracy: MeanStd::of(&main.iter().filter_map(f).collect::<Vec<_>>()),
        };
        Baselines {
            batch_hmm: of(|f| f.batch_hmm),
            dtw_1nn: of(|f| f.dtw_1nn),
        }
    });
    let orders = if cfg.orders > 1 {
        let mut per_order = vec![MeanStd::of(&acc).mean];
        for o in 1..cfg.orders {
            let r = cross_validate(demos, cfg, o, 0.0, progress)?;
            per_order.push(MeanStd::of(&r.iter().map(|f| f.accuracy).collect::<Vec<_>>()).mean);
        }
        let ms = MeanStd::of(&per_order);
        Some(OrderSpread {
            mean: ms.mean,
            std: ms.std,
            min: per_order.iter().cloned().fold(f64::INFINITY, f64::min),
            max: per_order.iter().cloned().fold(f64::NEG_INFINITY, f64::max),
            accuracy_per_order: per_order,
        })
    } else {
        None
    };
    let teacher_error = match cfg.teacher_error {
        Some(p) => {
            let r = cross_validate(demos, cfg, 0, p, progress)?;
            let of = |f: fn(&FoldResult) -> f64| MeanStd::of(&r.iter().map(f).collect::<Vec<_>>());
            let accuracy = of(|f| f.accuracy);
            Some(TeacherErrorRun {
                p,
                accuracy_change: accuracy.mean - MeanStd::of(&acc).mean,
                accuracy,
                wm_size: of(|f| f.wm_size as f64),
                ltm_size: of(|f| f.ltm_size as f64),
                concepts: of(|f| f.concepts as f64).mean,
            })
        }
        None => None,
    };
    // Figure 7 shows the last fold's prototypes.
    let last = main.last().expect("at least two folds");
    let n = last.prototypes.len();
    let mut dist = vec![0.0; n * n];
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(cfg.seed);
    for a in 0..n {
        for b in a + 1..n {
            let d = crate::hmm::generate::symmetric_distance(
                &last.prototypes[a].1,
                &last.prototypes[b].1,
                cfg.learner.distance_samples,
                &mut rng,
            );
            dist[a * n + b] = d;
            dist[b * n + a] = d;
        }
    }
    let coords = mds::classical_mds(&dist, n, 2);
    let proto_symbol_space = last
        .prototypes
        .iter()
        .zip(coords)
        .map(|((c, _), xy)| MdsPoint {
            concept: c.clone(),
            x: xy[0],
            y: xy[1],
        })
        .collect();
    let firsts: Vec<&[i8]> = main
        .iter()
        .map(|f| f.first_reinforcement.as_slice())
        .collect();
    let wms: Vec<Vec<f64>> = main
        .iter()
        .map(|f| f.wm_trace.iter().map(|&v| v as f64).collect())
        .collect();
    let ltms: Vec<Vec<f64>> = main
        .iter()
        .map(|f| f.ltm_trace.iter().map(|&v| v as f64).collect())
        .collect();
    let mut memory_trace = BTreeMap::new();
    memory_trace.insert(
        "wm".to_string(),
        mean_by_position(&wms.iter().map(|v| v.as_slice()).collect::<Vec<_>>()),
    );
    memory_trace.insert(
        "ltm".to_string(),
        mean_by_position(&ltms.iter().map(|v| v.as_slice()).collect::<Vec<_>>()),
    );
    let report = Report {
        dataset: dataset.to_string(),
        demos: demos.len(),
        folds: cfg.folds,
        seed: cfg.seed,
        accuracy: Accuracy {
            mean: MeanStd::of(&acc).mean,
            std: MeanStd::of(&acc).std,
            per_fold: acc,
        },
        wm_size: sizes(|f| f.wm_size),
        ltm_size: sizes(|f| f.ltm_size),
        prototypes_per_concept: main
            .iter()
            .map(|f| f.prototypes_per_concept.clone())
            .collect(),
        confusion: average_confusion(concept_names(demos), &main),
        teacher: TeacherStats {
            punishments_per_demo: MeanStd::of(
                &main
                    .iter()
                    .map(|f| f.punishments_per_demo)
                    .collect::<Vec<_>>(),
            )
            .mean,
            first_reinforcement: mean_by_position(&firsts),
        },
        baselines,
        memory_trace,
        proto_symbol_space,
        orders,
        teacher_error,
        open_set: if cfg.unseen_concepts > 0 {
            let samples: Vec<open_set::Sample> = main
                .iter()
                .flat_map(|f| f.open_set.iter().copied())
                .collect();
            let unseen = open_set::draw_unseen(demos, cfg.unseen_concepts, cfg.seed)?;
            Some(open_set::OpenSet::of(
                unseen,
                &RejectConfig::default(),
                &samples,
            ))
        } else {
            None
        },
        learner: cfg.learner.clone(),
        features: cfg.features.clone(),
        elapsed_seconds: started.elapsed().as_secs_f64(),
    };
    Ok(report)
}

/// Why an evaluation could not run.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// Training failed.
    #[error(transparent)]
    Hmm(#[from] HmmError),
    /// A fold count the data cannot support.
    #[error("cannot make {folds} folds of {demos} demos (need 2 <= folds <= demos)")]
    Folds {
        /// Asked for.
        folds: usize,
        /// Available.
        demos: usize,
    },
    /// A protocol the data cannot support.
    #[error("{why}")]
    Protocol {
        /// What is missing.
        why: String,
    },
}
