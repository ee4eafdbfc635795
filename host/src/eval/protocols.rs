//! Evaluation protocols for few demonstrations: the $1 study's user-dependent protocol (per subject and
//! drawing speed, `k` random demos of every label taught, one other demo of every label recalled) and
//! leave-one-subject-out. Every baseline runs on exactly the learner's training and test demos.

use std::collections::BTreeMap;

use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::open_set::Sample;
use super::{baselines, dollar1::Dollar1, EvalConfig, EvalError};
use crate::data::Demo;
use crate::hmm::{HmmError, Sequence};
use crate::learner::reject::{self, RejectConfig, Thresholds};
use crate::learner::{Learner, OracleTeacher};
use crate::progress::Progress;

/// The user-dependent protocol's parameters.
#[derive(Clone, Debug, PartialEq)]
pub struct UserDependent {
    /// Training demos per label, one curve point each.
    pub per_class: Vec<usize>,
    /// Random draws per group and `k`.
    pub repeats: usize,
    /// Groups are subjects alone (speeds pooled) instead of subject and speed.
    pub pool_speeds: bool,
}

/// The drawing condition of a demo: the part of its id between the subject and the file name
/// (`s02/medium/check01` → `medium`); empty when the id has fewer than three parts.
pub fn condition(d: &Demo) -> &str {
    let parts: Vec<&str> = d.id.split('/').collect();
    if parts.len() >= 3 {
        let start = parts[0].len() + 1;
        let end = d.id.len() - parts[parts.len() - 1].len() - 1;
        &d.id[start..end]
    } else {
        ""
    }
}

/// The demos of every group (subject, or subject and condition), groups in name order.
pub fn groups(
    demos: &[Demo],
    pool_speeds: bool,
) -> Result<BTreeMap<String, Vec<&Demo>>, EvalError> {
    let mut out: BTreeMap<String, Vec<&Demo>> = BTreeMap::new();
    for d in demos {
        let subject = d.subject.as_deref().ok_or_else(|| EvalError::Protocol {
            why: format!("demo {} names no subject", d.id),
        })?;
        let key = if pool_speeds || condition(d).is_empty() {
            subject.to_string()
        } else {
            format!("{subject}/{}", condition(d))
        };
        out.entry(key).or_default().push(d);
    }
    Ok(out)
}

/// One training step as the teacher saw it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Step {
    /// The demo's concept had been taught before in this run.
    pub known: bool,
    /// Punishments before the reward (or the new concept).
    pub punishments: usize,
    /// +1, −1, or 0 when memory was empty.
    pub first_reinforcement: i8,
}

/// What one run (a training list and a test list) measured.
#[derive(Clone, Debug, PartialEq)]
pub struct RunResult {
    /// Fraction of test demos the learner recalled as their concept.
    pub accuracy: f64,
    /// WM exemplars at the end.
    pub wm_size: usize,
    /// LTM prototypes at the end.
    pub ltm_size: usize,
    /// Concepts made.
    pub concepts: usize,
    /// Every training step, in order.
    pub steps: Vec<Step>,
    /// Baselines' accuracies on the same demos: batch HMM, DTW 1-NN, $1.
    pub baselines: Option<[f64; 3]>,
    /// With unseen concepts (`cfg.unseen_concepts`): every test demo's outcome under rejection.
    pub open_set: Vec<super::open_set::Sample>,
}

/// Teaches `train` in its order with the oracle teacher and recalls `test`; baselines on the same demos.
/// Accuracy counts the test demos of concepts taught; with `cfg.unseen_concepts`, every test demo is also
/// decided with rejection (a concept absent from `train` is unseen).
pub fn learn_and_recall(
    train: &[&Demo],
    test: &[&Demo],
    cfg: &EvalConfig,
    learner_seed: u64,
    with_baselines: bool,
) -> Result<RunResult, HmmError> {
    let feats = |d: &Demo| cfg.features.extract(d);
    let mut learner =
        Learner::with_features(cfg.learner.clone(), cfg.features.clone(), learner_seed);
    let mut teacher = OracleTeacher::new();
    let mut taught = std::collections::HashSet::new();
    let mut steps = Vec::with_capacity(train.len());
    for d in train {
        teacher.present(&d.concept);
        let o = learner.observe(&feats(d), &mut teacher)?;
        steps.push(Step {
            known: !taught.insert(d.concept.as_str()),
            punishments: o.punishments,
            first_reinforcement: o.first_reinforcement,
        });
    }
    let mem = &learner.memory;
    let name_of = |id| mem.concept(id).map(|c| c.name.as_str());
    let taught_test: Vec<&Demo> = test
        .iter()
        .copied()
        .filter(|d| taught.contains(d.concept.as_str()))
        .collect();
    let test_feats: Vec<Sequence> = taught_test.iter().map(|d| feats(d)).collect();
    let correct = taught_test
        .iter()
        .zip(&test_feats)
        .filter(|(d, x)| {
            learner.recall(x).and_then(|r| name_of(r.concept)) == Some(d.concept.as_str())
        })
        .count();
    let open_set = if cfg.unseen_concepts > 0 {
        let thresholds = Thresholds::calibrate(mem, &RejectConfig::default());
        test.iter()
            .map(|d| {
                let x = feats(d);
                let decision = reject::decide(mem, &thresholds, &learner.score(&x), x.len());
                Sample {
                    taught: taught.contains(d.concept.as_str()),
                    correct: decision.best.and_then(|(c, _)| name_of(c))
                        == Some(d.concept.as_str()),
                    slack: decision.slack,
                }
            })
            .collect()
    } else {
        Vec::new()
    };
    let baselines = if with_baselines {
        Some(run_baselines(
            train,
            &taught_test,
            &test_feats,
            cfg,
            learner_seed,
        )?)
    } else {
        None
    };
    Ok(RunResult {
        accuracy: correct as f64 / taught_test.len().max(1) as f64,
        wm_size: mem.wm_size(),
        ltm_size: mem.ltm_size(),
        concepts: mem.concepts.len(),
        steps,
        baselines,
        open_set,
    })
}

fn run_baselines(
    train: &[&Demo],
    test: &[&Demo],
    test_feats: &[Sequence],
    cfg: &EvalConfig,
    seed: u64,
) -> Result<[f64; 3], HmmError> {
    let labelled: Vec<(String, Sequence)> = train
        .iter()
        .map(|d| (d.label.clone(), cfg.features.extract(d)))
        .collect();
    let concept_of: BTreeMap<&str, &str> = train
        .iter()
        .map(|d| (d.label.as_str(), d.concept.as_str()))
        .collect();
    let batch = baselines::BatchHmm::fit(&cfg.learner.hmm, &labelled, seed ^ 0xBA7C)?;
    let strokes = |d: &Demo| d.points.iter().map(|p| [p.x, p.y]).collect::<Vec<_>>();
    let dollar = Dollar1::new(
        &train
            .iter()
            .map(|d| (d.label.clone(), strokes(d)))
            .collect::<Vec<_>>(),
    );
    let mut hits = [0usize; 3];
    for (d, x) in test.iter().zip(test_feats) {
        let is = |label: &str| usize::from(concept_of[label] == d.concept);
        hits[0] += is(batch.predict(x));
        hits[1] += is(baselines::dtw_1nn(&labelled, x));
        hits[2] += dollar.recognise(&strokes(d)).map_or(0, |(l, _)| is(l));
    }
    Ok(hits.map(|h| h as f64 / test.len().max(1) as f64))
}

/// One run of the user-dependent protocol: its group, `k`, repeat and what it measured.
#[derive(Clone, Debug)]
pub struct UserDependentRun {
    /// Subject (and condition) of the run.
    pub group: String,
    /// Training demos per label.
    pub k: usize,
    /// Repeat index.
    pub repeat: usize,
    /// The measurements.
    pub result: RunResult,
}

fn mix(seed: u64, parts: &[u64]) -> u64 {
    // SplitMix64 over the parts: distinct, well-spread seeds for every (group, k, repeat).
    let mut z = seed;
    for &p in parts {
        z = z.wrapping_add(0x9E37_79B9_7F4A_7C15 ^ p);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
    }
    z
}

/// The training demos (in presentation order) and test demos of one run: `k` demos of every label of the
/// group drawn at random, one other demo of every label as its test.
pub fn user_dependent_split<'a>(
    group: &[&'a Demo],
    k: usize,
    seed: u64,
) -> (Vec<&'a Demo>, Vec<&'a Demo>) {
    let mut by_label: BTreeMap<&str, Vec<&Demo>> = BTreeMap::new();
    for d in group {
        by_label.entry(d.label.as_str()).or_default().push(d);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut train, mut test) = (Vec::new(), Vec::new());
    for demos in by_label.values_mut() {
        demos.shuffle(&mut rng);
        train.extend_from_slice(&demos[..k]);
        test.push(demos[k]);
    }
    train.shuffle(&mut rng);
    (train, test)
}

/// One run of the user-dependent protocol exactly as [`user_dependent`] draws it: the training demos (in
/// presentation order) and test demos of repeat `repeat` at `k` of the group at `group_index` (groups in
/// name order, [`groups`]), and the seed its learner starts from.
pub fn user_dependent_draw<'a>(
    group: &[&'a Demo],
    seed: u64,
    k: usize,
    group_index: usize,
    repeat: usize,
) -> (Vec<&'a Demo>, Vec<&'a Demo>, u64) {
    let run_seed = mix(seed, &[k as u64, group_index as u64, repeat as u64]);
    let (train, test) = user_dependent_split(group, k, run_seed);
    (train, test, run_seed ^ 0x5EED)
}

/// Every run of the user-dependent protocol, on `cfg.threads` threads; runs in (k, group, repeat) order.
pub fn user_dependent(
    demos: &[Demo],
    cfg: &EvalConfig,
    ud: &UserDependent,
    progress: &dyn Progress,
) -> Result<Vec<UserDependentRun>, EvalError> {
    let groups = groups(demos, ud.pool_speeds)?;
    if ud.per_class.is_empty() || ud.per_class.contains(&0) || ud.repeats == 0 {
        return Err(EvalError::Protocol {
            why: "the user-dependent protocol needs k >= 1 demos per label and at least one repeat"
                .into(),
        });
    }
    let unseen = super::open_set::draw_unseen(demos, cfg.unseen_concepts, cfg.seed)?;
    let k_max = *ud.per_class.iter().max().expect("not empty");
    for (g, ds) in &groups {
        let mut counts: BTreeMap<&str, usize> = BTreeMap::new();
        for d in ds {
            *counts.entry(d.label.as_str()).or_default() += 1;
        }
        if let Some((label, n)) = counts.iter().find(|(_, &n)| n < k_max + 1) {
            return Err(EvalError::Protocol {
                why: format!(
                    "group {g} has {n} demos of {label}; k = {k_max} needs {} (k to teach, one to test)",
                    k_max + 1
                ),
            });
        }
    }
    let mut jobs = Vec::new();
    for &k in &ud.per_class {
        for (gi, g) in groups.keys().enumerate() {
            for r in 0..ud.repeats {
                jobs.push((k, gi, g.clone(), r));
            }
        }
    }
    let group_demos: Vec<&Vec<&Demo>> = groups.values().collect();
    let total: usize = jobs
        .iter()
        .map(|&(k, gi, _, _)| k * labels_in(group_demos[gi]))
        .sum();
    progress.start(total as u64, 0);
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results = std::sync::Mutex::new(Vec::new());
    std::thread::scope(|s| {
        for _ in 0..cfg.threads.max(1) {
            s.spawn(|| loop {
                let j = next.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                let Some((k, gi, g, r)) = jobs.get(j) else {
                    break;
                };
                let (mut train, test, learner_seed) =
                    user_dependent_draw(group_demos[*gi], cfg.seed, *k, *gi, *r);
                train.retain(|d| !unseen.contains(&d.concept));
                let res = learn_and_recall(&train, &test, cfg, learner_seed, cfg.baselines);
                progress.advance(train.len() as u64);
                let run = res.map(|result| UserDependentRun {
                    group: g.clone(),
                    k: *k,
                    repeat: *r,
                    result,
                });
                results.lock().expect("no worker panicked").push((j, run));
            });
        }
    });
    let mut results = results.into_inner().expect("no worker panicked");
    results.sort_by_key(|(j, _)| *j);
    results
        .into_iter()
        .map(|(_, r)| r.map_err(EvalError::from))
        .collect()
}

/// One held-out subject of the user-independent protocol.
#[derive(Clone, Debug)]
pub struct SubjectRun {
    /// The subject left out of training and recalled.
    pub subject: String,
    /// Training demos (every other subject's).
    pub train: usize,
    /// Test demos (all of this subject's).
    pub test: usize,
    /// The measurements.
    pub result: RunResult,
}

/// Leave one subject out: teach every other subject's demos in a seeded random order, recall all of the
/// held-out subject's; one run per subject, in name order, on `cfg.threads` threads.
pub fn user_independent(
    demos: &[Demo],
    cfg: &EvalConfig,
    progress: &dyn Progress,
) -> Result<Vec<SubjectRun>, EvalError> {
    let groups = groups(demos, true)?;
    if groups.len() < 2 {
        return Err(EvalError::Protocol {
            why: format!(
                "leaving one subject out needs at least two subjects, the data has {}",
                groups.len()
            ),
        });
    }
    let subjects: Vec<&String> = groups.keys().collect();
    progress.start(((subjects.len() - 1) * demos.len()) as u64, 0);
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results = std::sync::Mutex::new(Vec::new());
    std::thread::scope(|s| {
        for _ in 0..cfg.threads.max(1) {
            s.spawn(|| loop {
                let i = next.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                let Some(&subject) = subjects.get(i) else {
                    break;
                };
                let seed = mix(cfg.seed, &[i as u64]);
                let mut train: Vec<&Demo> = groups
                    .iter()
                    .filter(|(g, _)| *g != subject)
                    .flat_map(|(_, ds)| ds.iter().copied())
                    .collect();
                train.shuffle(&mut ChaCha8Rng::seed_from_u64(seed));
                let test = &groups[subject];
                let res = learn_and_recall(&train, test, cfg, seed ^ 0x5EED, cfg.baselines);
                progress.advance(train.len() as u64);
                let run = res.map(|result| SubjectRun {
                    subject: subject.clone(),
                    train: train.len(),
                    test: test.len(),
                    result,
                });
                results.lock().expect("no worker panicked").push((i, run));
            });
        }
    });
    let mut results = results.into_inner().expect("no worker panicked");
    results.sort_by_key(|(i, _)| *i);
    results
        .into_iter()
        .map(|(_, r)| r.map_err(EvalError::from))
        .collect()
}

fn labels_in(demos: &[&Demo]) -> usize {
    let mut l: Vec<&str> = demos.iter().map(|d| d.label.as_str()).collect();
    l.sort();
    l.dedup();
    l.len()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::Point;
    use crate::progress::Quiet;

    fn demo(id: &str, label: &str) -> Demo {
        Demo {
            id: id.into(),
            subject: Some(id.split('/').next().unwrap().into()),
            label: label.into(),
            concept: label.into(),
            points: vec![
                Point {
                    x: 0.0,
                    y: 0.0,
                    t_ms: None
                };
                2
            ],
        }
    }

    #[test]
    fn groups_are_subject_and_speed_unless_pooled() {
        let ds = vec![
            demo("s1/slow/a01", "a"),
            demo("s1/fast/a01", "a"),
            demo("s2/slow/a01", "a"),
        ];
        assert_eq!(condition(&ds[0]), "slow");
        assert_eq!(condition(&demo("s1/a01", "a")), "");
        assert_eq!(condition(&demo("s1/x/y/a01", "a")), "x/y");
        let g = groups(&ds, false).unwrap();
        assert_eq!(
            g.keys().collect::<Vec<_>>(),
            ["s1/fast", "s1/slow", "s2/slow"]
        );
        assert_eq!(groups(&ds, true).unwrap()["s1"].len(), 2);
        let mut anon = demo("x/y/z", "a");
        anon.subject = None;
        assert!(matches!(
            groups(&[anon], false),
            Err(EvalError::Protocol { why }) if why.contains("x/y/z")
        ));
    }

    #[test]
    fn a_split_teaches_k_of_every_label_and_tests_one_other() {
        let ds: Vec<Demo> = (0..30)
            .map(|i| demo(&format!("s1/m/{}{i:02}", i % 3), &format!("l{}", i % 3)))
            .collect();
        let group: Vec<&Demo> = ds.iter().collect();
        let (train, test) = user_dependent_split(&group, 4, 9);
        assert_eq!((train.len(), test.len()), (12, 3));
        for l in ["l0", "l1", "l2"] {
            assert_eq!(train.iter().filter(|d| d.label == l).count(), 4);
            assert_eq!(test.iter().filter(|d| d.label == l).count(), 1);
        }
        assert!(test.iter().all(|t| !train.iter().any(|d| d.id == t.id)));
        let again = user_dependent_split(&group, 4, 9);
        assert_eq!((train.clone(), test.clone()), again);
        assert_ne!(train, user_dependent_split(&group, 4, 10).0);
    }

    #[test]
    fn the_protocol_on_real_gestures_writes_the_curve_with_every_baseline() {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/dollar1/classes.jsonl");
        let demos: Vec<Demo> = crate::data::load(&path)
            .unwrap()
            .into_iter()
            .filter(|d| d.id.starts_with("s02/medium/") || d.id.starts_with("s03/fast/"))
            .collect();
        let cfg = EvalConfig {
            folds: 5,
            seed: 1,
            learner: Default::default(),
            features: Default::default(),
            orders: 1,
            teacher_error: None,
            baselines: true,
            threads: 2,
            unseen_concepts: 0,
        };
        let ud = UserDependent {
            per_class: vec![1, 2],
            repeats: 2,
            pool_speeds: false,
        };
        let runs = user_dependent(&demos, &cfg, &ud, &Quiet).unwrap();
        assert_eq!(runs.len(), 2 * 2 * 2);
        for r in &runs {
            assert_eq!(r.result.steps.len(), 16 * r.k);
            // Every label's first demo founds a concept; the others are of known concepts.
            assert_eq!(r.result.steps.iter().filter(|s| !s.known).count(), 16);
            // $1 with one or two templates per gesture of one subject and speed: the paper's ~97 %.
            assert!(r.result.baselines.unwrap()[2] >= 0.8, "{r:?}");
        }
        let ctx = super::super::curve::CurveContext {
            dataset: "classes",
            demos: demos.len(),
            seed: 1,
            protocol: &ud,
            learner: &cfg.learner,
            features: &cfg.features,
            elapsed_seconds: 0.0,
            unseen: &[],
        };
        let report = super::super::curve::CurveReport::new(&ctx, &runs);
        let dir = tempfile::tempdir().unwrap();
        report.write(dir.path()).unwrap();
        let json: serde_json::Value =
            serde_json::from_slice(&std::fs::read(dir.path().join("report.json")).unwrap())
                .unwrap();
        assert_eq!(json["protocol"], "user-dependent");
        assert_eq!(
            json["groups"],
            serde_json::json!(["s02/medium", "s03/fast"])
        );
        let p = &json["per_class"][1];
        assert_eq!(p["k"], 2);
        for key in ["batch_hmm", "dtw_1nn", "dollar1"] {
            let a = &p["baselines"][key]["accuracy"];
            assert!(
                a["mean"].as_f64().unwrap() > 0.8 && a["std"].is_number(),
                "{key}"
            );
        }
        assert!(p["accuracy"]["mean"].is_number() && p["wm_size"]["mean"].is_number());
        for f in ["report.md", "learning_curve.svg", "punishments.svg"] {
            assert!(dir.path().join(f).exists(), "{f}");
        }
        // Too few demos for the k asked: an error naming the group and the label.
        let few = UserDependent {
            per_class: vec![10],
            ..ud
        };
        let e = user_dependent(&demos, &cfg, &few, &Quiet).unwrap_err();
        assert!(e.to_string().contains("s02/medium has 10 demos of"), "{e}");
    }
}
