//! Rejection rules measured side by side on one learning run per split (host/README.md, Rejection), and
//! likelihood ratios against threshold models (`threshold_models_side_by_side`): each
//! rule's unseen demos rejected at the calibrated thresholds and at its best common shift with at most 5 %
//! of the taught demos falsely rejected. Ignored (minutes of CPU); run it with
//! `cargo test --release -p marionette-host --test open_set_rules -- --ignored --nocapture`
//! (`OPEN_SET_SEEDS=1,4`, `OPEN_SET_FOLDS=1` = folds 0.., `OPEN_SET_K=5`, `OPEN_SET_REPEATS=1` choose the
//! sub-sample).

use std::collections::BTreeMap;

use marionette_host::data::{self, Demo, FeatureConfig};
use marionette_host::eval::{folds, open_set, order_seed, protocols};
use marionette_host::hmm::Sequence;
use marionette_host::learner::reject::{self, per_frame, HeldOutDemo, RejectConfig, Thresholds};
use marionette_host::learner::{
    ConceptId, Judgment, Learner, LearnerConfig, Memory, ModelId, OracleTeacher, Teacher,
};

fn env_list(name: &str, default: &str) -> Vec<u64> {
    std::env::var(name)
        .unwrap_or_else(|_| default.into())
        .split(',')
        .map(|s| s.trim().parse().unwrap())
        .collect()
}

/// Per concept, per kept demo: its models' scores as calibration sees them (`reject::held_out`).
type HeldOut = BTreeMap<ConceptId, Vec<HeldOutDemo>>;

/// A test demo: taught or not, its concept, every model's score, its frames.
type TestDemo = (bool, String, Vec<(ModelId, f64)>, usize);

/// How a log-likelihood over T frames is normalised.
#[derive(Clone, Copy, Debug)]
enum Norm {
    PerFrame,
    PerSqrtFrame,
}

impl Norm {
    fn of(self, ll: f64, t: usize) -> f64 {
        match self {
            Norm::PerFrame => ll / t.max(1) as f64,
            Norm::PerSqrtFrame => ll / (t.max(1) as f64).sqrt(),
        }
    }
}

fn quantile(mut v: Vec<f64>, q: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    Some(v[(q * (v.len() - 1) as f64).floor() as usize])
}

/// A rule's thresholds: per model (a concept's models share one when per concept).
fn thresholds(
    mem: &Memory,
    h: &HeldOut,
    norm: Norm,
    per_model: bool,
    q: f64,
) -> BTreeMap<ModelId, f64> {
    let mut out = BTreeMap::new();
    let base = Thresholds::calibrate(mem, &RejectConfig::default());
    for (c, rows) in h {
        let best: Vec<(ModelId, f64)> = rows
            .iter()
            .filter_map(|d| {
                d.scores
                    .iter()
                    .map(|&(m, ll)| (m, norm.of(ll, d.frames)))
                    .max_by(|a, b| a.1.total_cmp(&b.1))
            })
            .collect();
        // Fewer than two held-out scores: the shipped rule's fallback, in this norm's units when per frame.
        let concept_t = if best.len() >= 2 {
            quantile(best.iter().map(|b| b.1).collect(), q)
        } else {
            None
        };
        for m in mem.models.iter().filter(|m| m.concept == *c) {
            let own: Vec<f64> = best.iter().filter(|b| b.0 == m.id).map(|b| b.1).collect();
            let t = if per_model && own.len() >= 5 {
                quantile(own, q)
            } else {
                concept_t
            };
            let t = t.unwrap_or_else(|| match norm {
                Norm::PerFrame => base.of(*c) + 0.25,
                Norm::PerSqrtFrame => f64::NEG_INFINITY,
            });
            out.insert(m.id, t);
        }
    }
    out
}

/// Thresholds that spend a false-rejection budget where it buys the most: every taught concept in turn
/// plays an unseen one (its kept demos, scored by the other concepts' models, land on the concept that wins
/// them), and each concept's threshold rises from its lowest held-out score, one held-out score at a time,
/// greedily where the most simulated unseen demos are rejected per taught demo given up, until `budget` of
/// the held-out scores are below their thresholds.
fn spent_thresholds(mem: &Memory, h: &HeldOut, budget: f64) -> BTreeMap<ModelId, f64> {
    let kinds = mem.ranked_kinds();
    let ranked: Vec<_> = mem
        .models
        .iter()
        .filter(|m| kinds.contains(&m.kind))
        .collect();
    let mut negatives: BTreeMap<ConceptId, Vec<f64>> = BTreeMap::new();
    for owner in &mem.models {
        for x in &owner.demos {
            let best = ranked
                .iter()
                .filter(|m| m.concept != owner.concept)
                .map(|m| (m.concept, per_frame(m.hmm.log_likelihood(x), x.len())))
                .max_by(|a, b| a.1.total_cmp(&b.1));
            if let Some((c, s)) = best {
                negatives.entry(c).or_default().push(s);
            }
        }
    }
    // Per concept: its held-out best scores, sorted; the threshold sits just above `at` of them.
    let mut pos: BTreeMap<ConceptId, Vec<f64>> = BTreeMap::new();
    for (c, rows) in h {
        let mut v: Vec<f64> = rows
            .iter()
            .filter_map(|d| {
                d.scores
                    .iter()
                    .map(|&(_, ll)| per_frame(ll, d.frames))
                    .max_by(f64::total_cmp)
            })
            .collect();
        v.sort_by(f64::total_cmp);
        pos.insert(*c, v);
    }
    let total: usize = pos.values().map(Vec::len).sum();
    let mut at: BTreeMap<ConceptId, usize> = pos.keys().map(|c| (*c, 0)).collect();
    let level = |c: &ConceptId, k: usize| -> f64 {
        let v = &pos[c];
        if k == 0 {
            v.first().map_or(f64::NEG_INFINITY, |s| s - 0.25)
        } else {
            // Just above the k-th lowest held-out score.
            v[k - 1] + 1e-9
        }
    };
    let rejected = |c: &ConceptId, t: f64| {
        negatives
            .get(c)
            .map_or(0, |n| n.iter().filter(|&&s| s < t).count())
    };
    let mut spent = 0;
    while (spent as f64) < budget * total as f64 {
        let mut best: Option<(f64, ConceptId, usize)> = None;
        for (c, v) in &pos {
            let k0 = at[c];
            let now = rejected(c, level(c, k0));
            for k in k0 + 1..=v.len().min(k0 + 8) {
                let gain = (rejected(c, level(c, k)) - now) as f64 / (k - k0) as f64;
                if best.is_none_or(|b| gain > b.0) {
                    best = Some((gain, *c, k));
                }
            }
        }
        let Some((gain, c, k)) = best else { break };
        if gain <= 0.0 {
            break;
        }
        spent += k - at[&c];
        at.insert(c, k);
    }
    let base = Thresholds::calibrate(mem, &RejectConfig::default());
    mem.models
        .iter()
        .map(|m| {
            let t = if pos.get(&m.concept).is_some_and(|v| v.len() >= 2) {
                level(&m.concept, at[&m.concept])
            } else {
                base.of(m.concept)
            };
            (m.id, t)
        })
        .collect()
}

/// One test demo's standing under a rule: taught, best concept right, slack, margin (per frame).
type Row = (bool, bool, f64, f64);

fn rows_of(mem: &Memory, th: &BTreeMap<ModelId, f64>, norm: Norm, tests: &[TestDemo]) -> Vec<Row> {
    let none = Thresholds::default();
    tests
        .iter()
        .map(|(taught, concept, scores, t)| {
            let d = reject::decide(mem, &none, scores, *t);
            let Some((c, m)) = d.best else {
                return (*taught, false, f64::NEG_INFINITY, 0.0);
            };
            let ll = scores.iter().find(|s| s.0 == m).unwrap().1;
            let right = mem.concept(c).unwrap().name == *concept;
            (*taught, right, norm.of(ll, *t) - th[&m], d.margin)
        })
        .collect()
}

/// (unseen rejected, taught rejected) at shift 0, and the best shift's with <= 5 % taught rejected.
fn figures(rows: &[Row], margin_below: f64) -> (f64, f64, f64, f64) {
    let samples: Vec<open_set::Sample> = rows
        .iter()
        .map(|&(taught, correct, slack, margin)| open_set::Sample {
            taught,
            correct,
            // A margin below `margin_below` rejects at every shift.
            slack: if margin < margin_below {
                f64::NEG_INFINITY
            } else {
                slack
            },
        })
        .collect();
    let at0 = open_set::at_shift(&samples, 0.0);
    let best = open_set::trade_off(&samples, 400)
        .into_iter()
        .filter(|t| t.taught_rejected <= 0.05)
        .map(|t| (t.unseen_rejected, t.taught_rejected))
        .max_by(|a, b| a.0.total_cmp(&b.0))
        .unwrap_or((0.0, 0.0));
    (at0.unseen_rejected, at0.taught_rejected, best.0, best.1)
}

struct Split {
    mem: Memory,
    tests: Vec<TestDemo>,
}

fn learn(train: &[&Demo], test: &[&Demo], unseen: &[String], seed: u64) -> Split {
    let feats = FeatureConfig::default();
    let mut l = Learner::new(LearnerConfig::default(), seed);
    let mut teacher = OracleTeacher::new();
    for d in train.iter().filter(|d| !unseen.contains(&d.concept)) {
        teacher.present(&d.concept);
        l.observe(&feats.extract(d), &mut teacher).unwrap();
    }
    let tests = test
        .iter()
        .map(|d| {
            let x: Sequence = feats.extract(d);
            (
                !unseen.contains(&d.concept),
                d.concept.clone(),
                l.score(&x),
                x.len(),
            )
        })
        .collect();
    Split {
        mem: l.memory,
        tests,
    }
}

#[test]
#[ignore = "minutes of CPU: a measurement, see host/README.md"]
fn rejection_rules_side_by_side() {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/dollar1/classes.jsonl");
    let demos = data::load(&path).unwrap();
    let seeds = env_list("OPEN_SET_SEEDS", "1,4");
    let n_folds = env_list("OPEN_SET_FOLDS", "1")[0] as usize;
    let k = env_list("OPEN_SET_K", "5")[0] as usize;
    let repeats = env_list("OPEN_SET_REPEATS", "1")[0];
    let mut splits: BTreeMap<&str, Vec<Split>> = BTreeMap::new();
    for &seed in &seeds {
        let unseen = open_set::draw_unseen(&demos, 4, seed).unwrap();
        for fold in 0..n_folds {
            let (train, test) = folds::split(&demos, 5, fold, seed, order_seed(seed, fold, 0));
            let train: Vec<&Demo> = train.iter().collect();
            let test: Vec<&Demo> = test.iter().collect();
            splits.entry("5-fold").or_default().push(learn(
                &train,
                &test,
                &unseen,
                order_seed(seed, fold, 0) ^ 0x5EED,
            ));
        }
        for (g, group) in protocols::groups(&demos, false).unwrap() {
            for r in 0..repeats {
                let s = seed ^ (r << 32) ^ g.len() as u64;
                let (train, test) = protocols::user_dependent_split(&group, k, s);
                splits.entry("user-dependent").or_default().push(learn(
                    &train,
                    &test,
                    &unseen,
                    s ^ 0x5EED,
                ));
            }
        }
    }
    for (protocol, splits) in &splits {
        let held: Vec<_> = splits.iter().map(|s| reject::held_out(&s.mem)).collect();
        let rule = |name: &str, norm: Norm, per_model: bool, q: f64, margin_below: f64| {
            let mut rows = Vec::new();
            for (s, h) in splits.iter().zip(&held) {
                let th = thresholds(&s.mem, h, norm, per_model, q);
                rows.extend(rows_of(&s.mem, &th, norm, &s.tests));
            }
            let (u0, t0, u5, t5) = figures(&rows, margin_below);
            println!(
                "{protocol} | {name} | q {q} | {:.1} % / {:.1} % at the quantile | {:.1} % at {:.1} % taught rejected",
                100.0 * u0,
                100.0 * t0,
                100.0 * u5,
                100.0 * t5
            );
        };
        // The shipped rule first (its margin 0.25 is a shift here).
        rule(
            "per concept, ll/T",
            Norm::PerFrame,
            false,
            0.1,
            f64::NEG_INFINITY,
        );
        rule(
            "per concept, ll/T",
            Norm::PerFrame,
            false,
            0.05,
            f64::NEG_INFINITY,
        );
        rule(
            "per concept, ll/T",
            Norm::PerFrame,
            false,
            0.0,
            f64::NEG_INFINITY,
        );
        rule(
            "per concept, ll/sqrt(T)",
            Norm::PerSqrtFrame,
            false,
            0.1,
            f64::NEG_INFINITY,
        );
        rule(
            "per model (demos it wins), ll/T",
            Norm::PerFrame,
            true,
            0.1,
            f64::NEG_INFINITY,
        );
        rule(
            "per model (demos it wins), ll/sqrt(T)",
            Norm::PerSqrtFrame,
            true,
            0.1,
            f64::NEG_INFINITY,
        );
        for budget in [0.03, 0.05, 0.1] {
            let mut rows = Vec::new();
            for (s, h) in splits.iter().zip(&held) {
                let th = spent_thresholds(&s.mem, h, budget);
                rows.extend(rows_of(&s.mem, &th, Norm::PerFrame, &s.tests));
            }
            let (u0, t0, u5, t5) = figures(&rows, f64::NEG_INFINITY);
            println!(
                "{protocol} | per concept, ll/T, budget {budget} spent on simulated unseen concepts | {:.1} % / {:.1} % as calibrated | {:.1} % at {:.1} % taught rejected",
                100.0 * u0,
                100.0 * t0,
                100.0 * u5,
                100.0 * t5
            );
        }
        for mb in [0.05, 0.1, 0.2] {
            rule(
                &format!("per concept, ll/T, and margin over the runner-up < {mb} rejects"),
                Norm::PerFrame,
                false,
                0.1,
                mb,
            );
        }
    }
}

/// The oracle, counting its punishments and the "is it a new concept?" questions it is asked.
#[derive(Default)]
struct Counting {
    inner: OracleTeacher,
    punished: usize,
    said_new: usize,
    said_known: usize,
}

impl Teacher for Counting {
    fn judge(&mut self, concept: ConceptId) -> Judgment {
        let j = self.inner.judge(concept);
        self.punished += usize::from(j == Judgment::Punish);
        j
    }
    fn name_new_concept(&mut self, concept: ConceptId) -> String {
        self.inner.name_new_concept(concept)
    }
    fn is_new_concept(&mut self) -> bool {
        let new = self.inner.is_new_concept();
        if new {
            self.said_new += 1;
        } else {
            self.said_known += 1;
        }
        new
    }
}

/// One teaching of `train` (with rejection or not), then recall of `test`: the counts and the memory.
fn teach_counting(
    train: &[&Demo],
    test: &[&Demo],
    seed: u64,
    rejects: bool,
) -> (Counting, usize, Memory) {
    let feats = FeatureConfig::default();
    let mut l = Learner::new(LearnerConfig::default(), seed);
    if rejects {
        l.memory.reject = Some(RejectConfig::default());
    }
    let mut t = Counting::default();
    for d in train {
        t.inner.present(&d.concept);
        l.observe(&feats.extract(d), &mut t).unwrap();
    }
    let right = test
        .iter()
        .filter(|d| {
            l.recall(&feats.extract(d))
                .and_then(|r| l.memory.concept(r.concept).map(|c| c.name == d.concept))
                .unwrap_or(false)
        })
        .count();
    (t, right, l.memory)
}

/// `teach --reject`'s question measured: every split taught twice by the oracle, once by a memory that
/// rejects (a demo it rejects asks "is it a new concept?" first) and once by one that does not, on the
/// same draws; punishments, questions (answered new / known) and recall accuracy on the split's test
/// demos. All concepts are taught (no open set): the question only changes the dialogue.
#[test]
#[ignore = "minutes of CPU: a measurement, see host/README.md"]
fn punishments_saved_by_asking_if_a_rejected_demo_is_new() {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/dollar1/classes.jsonl");
    let demos = data::load(&path).unwrap();
    let seeds = env_list("OPEN_SET_SEEDS", "1,4");
    let k = env_list("OPEN_SET_K", "5")[0] as usize;
    let n_folds = env_list("OPEN_SET_FOLDS", "0")[0] as usize;
    let mut splits: Vec<(&str, Vec<Demo>, Vec<Demo>, u64)> = Vec::new();
    for &seed in &seeds {
        for (g, group) in protocols::groups(&demos, false).unwrap() {
            let s = seed ^ g.len() as u64;
            let (train, test) = protocols::user_dependent_split(&group, k, s);
            splits.push((
                "user-dependent",
                train.into_iter().cloned().collect(),
                test.into_iter().cloned().collect(),
                s ^ 0x5EED,
            ));
        }
        for fold in 0..n_folds {
            let (train, test) = folds::split(&demos, 5, fold, seed, order_seed(seed, fold, 0));
            splits.push(("5-fold", train, test, order_seed(seed, fold, 0) ^ 0x5EED));
        }
    }
    for protocol in ["user-dependent", "5-fold"] {
        let (mut n, mut tests, mut concepts) = (0, 0, 0);
        let [mut plain_p, mut asked_p, mut said_new, mut said_known, mut plain_r, mut asked_r] =
            [0; 6];
        let mut same = 0;
        for (_, train, test, seed) in splits.iter().filter(|s| s.0 == protocol) {
            let train: Vec<&Demo> = train.iter().collect();
            let test: Vec<&Demo> = test.iter().collect();
            let (plain, pr, pm) = teach_counting(&train, &test, *seed, false);
            let (asked, ar, am) = teach_counting(&train, &test, *seed, true);
            n += 1;
            tests += test.len();
            concepts += pm.concepts.len();
            plain_p += plain.punished;
            asked_p += asked.punished;
            said_new += asked.said_new;
            said_known += asked.said_known;
            plain_r += pr;
            asked_r += ar;
            same += usize::from(pm.models == am.models && pm.concepts == am.concepts);
        }
        if n == 0 {
            continue;
        }
        let demos_taught: usize = splits
            .iter()
            .filter(|s| s.0 == protocol)
            .map(|s| s.1.len())
            .sum();
        println!(
            "{protocol} (k = {k}), seeds {seeds:?}, {n} splits, {demos_taught} demos taught, {concepts} concepts: \
             punishments {plain_p} without rejection, {asked_p} with the question ({:.1} % saved); questions \
             {} ({said_new} new, {said_known} known: {:.1} % of the demos); recall accuracy {:.2} % without, \
             {:.2} % with; the same memory (models and concepts) in {same} of {n} splits",
            100.0 * (plain_p - asked_p) as f64 / plain_p.max(1) as f64,
            said_new + said_known,
            100.0 * (said_new + said_known) as f64 / demos_taught as f64,
            100.0 * plain_r as f64 / tests as f64,
            100.0 * asked_r as f64 / tests as f64,
        );
        assert_eq!(
            same, n,
            "with the oracle the question changes only the dialogue"
        );
        assert!(asked_p <= plain_p);
    }
}

/// Lee & Kim's threshold model (IEEE PAMI 1999): an ergodic HMM of `states`, each keeping its own
/// self-transition `stay[j]`, every other transition out of it shared evenly by the other states, so it
/// explains any recombination of the taught models' strokes. Scored in O(N) per frame (the transitions
/// into a state are its stay plus the common pool minus its own share).
struct ThresholdModel {
    states: Vec<marionette_host::hmm::Gaussian>,
    stay: Vec<f64>,
}

impl ThresholdModel {
    /// All states of every model recall ranks.
    fn of_all_states(mem: &Memory) -> ThresholdModel {
        let kinds = mem.ranked_kinds();
        let mut states = Vec::new();
        let mut stay = Vec::new();
        for m in mem.models.iter().filter(|m| kinds.contains(&m.kind)) {
            let n = m.hmm.n_states();
            for (j, g) in m.hmm.states().iter().enumerate() {
                states.push(g.clone());
                stay.push(m.hmm.trans()[j * n + j].clamp(0.0, 0.999));
            }
        }
        ThresholdModel { states, stay }
    }

    /// `k` states: k-means (Lloyd, k-means++ seeding with `seed`) of every ranked state's mean, each cluster
    /// one Gaussian matching its members' moments, its stay their mean stay.
    fn reduced(mem: &Memory, k: usize, seed: u64) -> ThresholdModel {
        use marionette_host::hmm::{CovMatrix, Gaussian};
        use rand::{Rng, SeedableRng};
        let all = ThresholdModel::of_all_states(mem);
        let d = all.states[0].dim();
        let means: Vec<&[f64]> = all.states.iter().map(|g| g.mean()).collect();
        let sq = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut centres: Vec<Vec<f64>> = vec![means[rng.gen_range(0..means.len())].to_vec()];
        while centres.len() < k.min(means.len()) {
            let d2: Vec<f64> = means
                .iter()
                .map(|m| {
                    centres
                        .iter()
                        .map(|c| sq(m, c))
                        .fold(f64::INFINITY, f64::min)
                })
                .collect();
            let total: f64 = d2.iter().sum();
            if total <= 0.0 {
                break;
            }
            let mut r = rng.gen_range(0.0..total);
            let mut pick = 0;
            for (i, w) in d2.iter().enumerate() {
                if r < *w {
                    pick = i;
                    break;
                }
                r -= w;
            }
            centres.push(means[pick].to_vec());
        }
        let mut of = vec![0usize; means.len()];
        for _ in 0..30 {
            for (i, m) in means.iter().enumerate() {
                of[i] = (0..centres.len())
                    .min_by(|&a, &b| sq(m, &centres[a]).total_cmp(&sq(m, &centres[b])))
                    .unwrap();
            }
            for (c, centre) in centres.iter_mut().enumerate() {
                let members: Vec<usize> = (0..means.len()).filter(|&i| of[i] == c).collect();
                if members.is_empty() {
                    continue;
                }
                for (x, v) in centre.iter_mut().enumerate() {
                    *v = members.iter().map(|&i| means[i][x]).sum::<f64>() / members.len() as f64;
                }
            }
        }
        let mut states = Vec::new();
        let mut stay = Vec::new();
        for (c, centre) in centres.iter().enumerate() {
            let members: Vec<usize> = (0..means.len()).filter(|&i| of[i] == c).collect();
            if members.is_empty() {
                continue;
            }
            let mut cov = CovMatrix::zeros(d, d);
            for &i in &members {
                let g = &all.states[i];
                let dm = nalgebra::DVector::from_iterator(
                    d,
                    g.mean().iter().zip(centre).map(|(a, b)| a - b),
                );
                cov += g.cov() + &dm * dm.transpose();
            }
            cov /= members.len() as f64;
            states.push(Gaussian::new(centre.clone(), cov).unwrap());
            stay.push(members.iter().map(|&i| all.stay[i]).sum::<f64>() / members.len() as f64);
        }
        ThresholdModel { states, stay }
    }

    /// A universal background model: one ergodic HMM of `k` states fitted to every demo the memory keeps.
    fn background(mem: &Memory, k: usize, seed: u64) -> ThresholdModel {
        use marionette_host::hmm::{HmmConfig, Init, Topology};
        use rand::SeedableRng;
        let seqs: Vec<Sequence> = mem
            .models
            .iter()
            .flat_map(|m| m.demos.iter().cloned())
            .collect();
        let cfg = HmmConfig {
            n_states: k,
            topology: Topology::Ergodic,
            init: Init::KMeansGmm,
            max_iter: 10,
            ..Default::default()
        };
        let w = vec![1.0; seqs.len()];
        let (hmm, _) = cfg
            .fit(&seqs, &w, &mut rand_chacha::ChaCha8Rng::seed_from_u64(seed))
            .unwrap();
        let n = hmm.n_states();
        ThresholdModel {
            states: hmm.states().to_vec(),
            stay: (0..n).map(|j| hmm.trans()[j * n + j].min(0.999)).collect(),
        }
    }

    fn log_likelihood(&self, x: &Sequence) -> f64 {
        let n = self.states.len();
        let other = (n.max(2) - 1) as f64;
        let mut alpha = vec![1.0 / n as f64; n];
        let mut total = 0.0;
        let mut logb = vec![0.0; n];
        for t in 0..x.len() {
            let f = x.frame(t);
            for (l, g) in logb.iter_mut().zip(&self.states) {
                *l = g.log_density(f);
            }
            let top = logb.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            if t > 0 {
                let pool: f64 = alpha
                    .iter()
                    .zip(&self.stay)
                    .map(|(a, s)| a * (1.0 - s))
                    .sum();
                let prev = alpha.clone();
                for j in 0..n {
                    let leave = prev[j] * (1.0 - self.stay[j]);
                    alpha[j] = prev[j] * self.stay[j] + (pool - leave) / other;
                }
            }
            let mut sum = 0.0;
            for (a, l) in alpha.iter_mut().zip(&logb) {
                *a *= (l - top).exp();
                sum += *a;
            }
            total += top + sum.ln();
            for a in &mut alpha {
                *a /= sum;
            }
        }
        total
    }
}

/// Per concept, the kept demos' sequences in `reject::held_out`'s order.
fn held_out_sequences(mem: &Memory) -> BTreeMap<ConceptId, Vec<&Sequence>> {
    mem.concepts
        .iter()
        .map(|c| {
            let xs = mem
                .models
                .iter()
                .filter(|m| m.concept == c.id)
                .flat_map(|m| m.demos.iter())
                .collect();
            (c.id, xs)
        })
        .collect()
}

/// How one kind of threshold model is made from a memory.
type MakeThresholdModel = Box<dyn Fn(&Memory) -> ThresholdModel>;

/// Likelihood-ratio rules against threshold models, beside the shipped rule, on the same splits.
#[test]
#[ignore = "minutes of CPU: a measurement, see host/README.md"]
fn threshold_models_side_by_side() {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/dollar1/classes.jsonl");
    let demos = data::load(&path).unwrap();
    let seeds = env_list("OPEN_SET_SEEDS", "1,4");
    let n_folds = env_list("OPEN_SET_FOLDS", "1")[0] as usize;
    let k = env_list("OPEN_SET_K", "5")[0] as usize;
    let only = std::env::var("OPEN_SET_PROTOCOL").unwrap_or_default();
    let mut splits: BTreeMap<&str, Vec<(Split, Vec<Sequence>)>> = BTreeMap::new();
    let with_seqs = |train: &[&Demo], test: &[&Demo], unseen: &[String], seed: u64| {
        let feats = FeatureConfig::default();
        let xs = test.iter().map(|d| feats.extract(d)).collect();
        (learn(train, test, unseen, seed), xs)
    };
    for &seed in &seeds {
        let unseen = open_set::draw_unseen(&demos, 4, seed).unwrap();
        if only != "user-dependent" {
            for fold in 0..n_folds {
                let (train, test) = folds::split(&demos, 5, fold, seed, order_seed(seed, fold, 0));
                let train: Vec<&Demo> = train.iter().collect();
                let test: Vec<&Demo> = test.iter().collect();
                let s = order_seed(seed, fold, 0) ^ 0x5EED;
                splits
                    .entry("5-fold")
                    .or_default()
                    .push(with_seqs(&train, &test, &unseen, s));
            }
        }
        if only != "5-fold" {
            for (g, group) in protocols::groups(&demos, false).unwrap() {
                let s = seed ^ g.len() as u64;
                let (train, test) = protocols::user_dependent_split(&group, k, s);
                splits.entry("user-dependent").or_default().push(with_seqs(
                    &train,
                    &test,
                    &unseen,
                    s ^ 0x5EED,
                ));
            }
        }
    }
    let kinds: Vec<(&str, MakeThresholdModel)> = vec![
        (
            "all states (Lee & Kim)",
            Box::new(ThresholdModel::of_all_states),
        ),
        (
            "k-means 16 states",
            Box::new(|m| ThresholdModel::reduced(m, 16, 7)),
        ),
        (
            "k-means 32 states",
            Box::new(|m| ThresholdModel::reduced(m, 32, 7)),
        ),
        (
            "background HMM 16 states",
            Box::new(|m| ThresholdModel::background(m, 16, 7)),
        ),
    ];
    for (protocol, splits) in &splits {
        // The shipped rule on these splits, for reference.
        let mut shipped = Vec::new();
        for (s, _) in splits {
            let h = reject::held_out(&s.mem);
            let th = thresholds(&s.mem, &h, Norm::PerFrame, false, 0.1);
            shipped.push(rows_of(&s.mem, &th, Norm::PerFrame, &s.tests));
        }
        let (u0, t0, u5, t5) = figures(&shipped.concat(), f64::NEG_INFINITY);
        println!(
            "{protocol} | shipped per concept ll/T | {:.1} % / {:.1} % | {:.1} % at {:.1} %",
            100.0 * u0,
            100.0 * t0,
            100.0 * u5,
            100.0 * t5
        );
        for (name, make) in &kinds {
            let started = std::time::Instant::now();
            // Rows: (global ratio, per-concept ratio, min(shipped, per-concept ratio)).
            let (mut global, mut per_concept, mut both) = (Vec::new(), Vec::new(), Vec::new());
            let (mut pooled2, mut pooled5) = (Vec::new(), Vec::new());
            let mut states = 0;
            for ((s, xs), ship) in splits.iter().zip(&shipped) {
                let tm = make(&s.mem);
                states = states.max(tm.states.len());
                let h = reject::held_out(&s.mem);
                let seqs = held_out_sequences(&s.mem);
                let mut th: BTreeMap<ConceptId, f64> = BTreeMap::new();
                let mut pooled = Vec::new();
                for (c, rows) in &h {
                    let ratios: Vec<f64> = rows
                        .iter()
                        .zip(&seqs[c])
                        .filter_map(|(d, x)| {
                            let best = d.scores.iter().map(|s| s.1).max_by(f64::total_cmp)?;
                            Some(per_frame(best - tm.log_likelihood(x), d.frames))
                        })
                        .collect();
                    pooled.extend(&ratios);
                    th.insert(*c, quantile(ratios, 0.1).unwrap_or(f64::NEG_INFINITY));
                }
                let pooled_q: Vec<f64> = [0.02, 0.05]
                    .iter()
                    .map(|&q| quantile(pooled.clone(), q).unwrap_or(f64::NEG_INFINITY))
                    .collect();
                let none = Thresholds::default();
                for (((taught, concept, scores, t), x), ship_row) in
                    s.tests.iter().zip(xs).zip(ship)
                {
                    let d = reject::decide(&s.mem, &none, scores, *t);
                    let Some((c, m)) = d.best else { continue };
                    let ll = scores.iter().find(|s| s.0 == m).unwrap().1;
                    let right = s.mem.concept(c).unwrap().name == *concept;
                    let r = per_frame(ll - tm.log_likelihood(x), *t);
                    global.push((*taught, right, r, d.margin));
                    pooled2.push((*taught, right, r - pooled_q[0], d.margin));
                    pooled5.push((*taught, right, r - pooled_q[1], d.margin));
                    let pc = r - th[&c];
                    per_concept.push((*taught, right, pc, d.margin));
                    both.push((*taught, right, pc.min(ship_row.2), d.margin));
                }
            }
            for (rule, rows) in [
                ("global ratio", &global),
                (
                    "one threshold: 2 % quantile of all held-out ratios",
                    &pooled2,
                ),
                (
                    "one threshold: 5 % quantile of all held-out ratios",
                    &pooled5,
                ),
                ("per-concept 10 % quantile of the ratio", &per_concept),
                ("min(shipped slack, per-concept ratio slack)", &both),
            ] {
                let (u0, t0, u5, t5) = figures(rows, f64::NEG_INFINITY);
                println!(
                    "{protocol} | {name} ({states} states) | {rule} | {:.1} % / {:.1} % | {:.1} % at {:.1} % | {:.0} s",
                    100.0 * u0,
                    100.0 * t0,
                    100.0 * u5,
                    100.0 * t5,
                    started.elapsed().as_secs_f64()
                );
            }
        }
    }
}
