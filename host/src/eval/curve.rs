//! The user-dependent protocol's report: accuracy against demos per label (`report.json`, `report.md`)
//! for the learner and every baseline, and the teacher's punishments along training.

use super::report::md_text;
use std::collections::BTreeMap;
use std::fmt::Write as _;

use serde::Serialize;

use super::protocols::{UserDependent, UserDependentRun};
use super::report::{Baseline, MeanStd};
use crate::data::FeatureConfig;
use crate::learner::reject::RejectConfig;
use crate::learner::LearnerConfig;

/// A rate measured in the first and second half of every run's training, pooled over runs.
#[derive(Clone, Debug, Serialize)]
pub struct Halves {
    /// Over the whole of training.
    pub all: f64,
    /// Over the first half of each run's training demos.
    pub first_half: f64,
    /// Over the second half.
    pub second_half: f64,
    /// Demos counted (all, first half, second half).
    pub demos: [usize; 3],
}

/// The three baselines of one curve point.
#[derive(Clone, Debug, Serialize)]
pub struct CurveBaselines {
    /// One HMM per label, batch-trained.
    pub batch_hmm: Baseline,
    /// DTW 1-nearest-neighbour on the learner's features.
    pub dtw_1nn: Baseline,
    /// The $1 recognizer on the raw strokes.
    pub dollar1: Baseline,
}

/// Everything measured at one `k`.
#[derive(Clone, Debug, Serialize)]
pub struct CurvePoint {
    /// Training demos per label.
    pub k: usize,
    /// Runs (groups × repeats).
    pub runs: usize,
    /// The learner's recall accuracy over runs.
    pub accuracy: MeanStd,
    /// Mean accuracy of each group over its repeats.
    pub accuracy_per_group: BTreeMap<String, f64>,
    /// Punishments per training demo (every demo: a new concept's first costs one per concept known).
    pub punishments_per_demo: f64,
    /// Punishments per training demo of a concept already taught in the run.
    pub punishments_known: Halves,
    /// Fraction of those demos whose first guess was rewarded.
    pub first_reward_known: Halves,
    /// WM exemplars at the end of training.
    pub wm_size: MeanStd,
    /// LTM prototypes at the end of training.
    pub ltm_size: MeanStd,
    /// Concepts made (the labels' concepts when the learner never splits or merges one).
    pub concepts: MeanStd,
    /// Baselines on the same training and test demos.
    pub baselines: Option<CurveBaselines>,
    /// Mean punishments at each training position over runs, every demo.
    pub punishments_along_training: Vec<f64>,
    /// The same over demos of concepts already taught (`null` where no run had one there).
    pub punishments_along_training_known: Vec<Option<f64>>,
    /// With unseen concepts: rejection over every run's test demos (absent otherwise).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub open_set: Option<super::open_set::OpenSet>,
}

/// `report.json` of the user-dependent protocol.
#[derive(Clone, Debug, Serialize)]
pub struct CurveReport {
    /// The data file or folder.
    pub dataset: String,
    /// Always `user-dependent`.
    pub protocol: &'static str,
    /// Demos in the data.
    pub demos: usize,
    /// The seed of every draw, order and learner.
    pub seed: u64,
    /// Draws per group and `k`.
    pub repeats: usize,
    /// Speeds pooled into one group per subject.
    pub pool_speeds: bool,
    /// The groups (subject, or subject/speed).
    pub groups: Vec<String>,
    /// The learner's rules (`paper` or the measured default).
    pub rules: String,
    /// One entry per `k`.
    pub per_class: Vec<CurvePoint>,
    /// The learner's configuration.
    pub learner: LearnerConfig,
    /// Perception's configuration.
    pub features: FeatureConfig,
    /// Wall-clock seconds of the whole evaluation.
    pub elapsed_seconds: f64,
}

fn halves(runs: &[&UserDependentRun], value: impl Fn(&super::protocols::Step) -> f64) -> Halves {
    let (mut sum, mut n) = ([0.0; 3], [0usize; 3]);
    for r in runs {
        let len = r.result.steps.len();
        for (i, s) in r.result.steps.iter().enumerate().filter(|(_, s)| s.known) {
            let half = if 2 * i < len { 1 } else { 2 };
            for h in [0, half] {
                sum[h] += value(s);
                n[h] += 1;
            }
        }
    }
    let rate = |h: usize| if n[h] > 0 { sum[h] / n[h] as f64 } else { 0.0 };
    Halves {
        all: rate(0),
        first_half: rate(1),
        second_half: rate(2),
        demos: n,
    }
}

/// Summarises the runs of one `k`.
pub fn curve_point(k: usize, runs: &[&UserDependentRun], unseen: &[String]) -> CurvePoint {
    let of = |f: &dyn Fn(&UserDependentRun) -> f64| {
        MeanStd::of(&runs.iter().map(|r| f(r)).collect::<Vec<_>>())
    };
    let mut per_group: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    for r in runs {
        per_group
            .entry(r.group.clone())
            .or_default()
            .push(r.result.accuracy);
    }
    let steps: usize = runs.iter().map(|r| r.result.steps.len()).sum();
    let punished: usize = runs
        .iter()
        .flat_map(|r| r.result.steps.iter().map(|s| s.punishments))
        .sum();
    let len = runs.iter().map(|r| r.result.steps.len()).max().unwrap_or(0);
    let mut along = vec![(0.0, 0usize); len];
    let mut along_known = vec![(0.0, 0usize); len];
    for r in runs {
        for (i, s) in r.result.steps.iter().enumerate() {
            along[i].0 += s.punishments as f64;
            along[i].1 += 1;
            if s.known {
                along_known[i].0 += s.punishments as f64;
                along_known[i].1 += 1;
            }
        }
    }
    let baselines = runs.iter().all(|r| r.result.baselines.is_some()).then(|| {
        let b = |i: usize| Baseline {
            accuracy: of(&|r| r.result.baselines.expect("checked")[i]),
        };
        CurveBaselines {
            batch_hmm: b(0),
            dtw_1nn: b(1),
            dollar1: b(2),
        }
    });
    CurvePoint {
        k,
        runs: runs.len(),
        accuracy: of(&|r| r.result.accuracy),
        accuracy_per_group: per_group
            .into_iter()
            .map(|(g, v)| (g, MeanStd::of(&v).mean))
            .collect(),
        punishments_per_demo: punished as f64 / steps.max(1) as f64,
        punishments_known: halves(runs, |s| s.punishments as f64),
        first_reward_known: halves(runs, |s| f64::from(u8::from(s.first_reinforcement == 1))),
        wm_size: of(&|r| r.result.wm_size as f64),
        ltm_size: of(&|r| r.result.ltm_size as f64),
        concepts: of(&|r| r.result.concepts as f64),
        baselines,
        punishments_along_training: along.iter().map(|(s, n)| s / (*n).max(1) as f64).collect(),
        punishments_along_training_known: along_known
            .iter()
            .map(|(s, n)| (*n > 0).then(|| s / *n as f64))
            .collect(),
        open_set: (!unseen.is_empty()).then(|| {
            let samples: Vec<_> = runs
                .iter()
                .flat_map(|r| r.result.open_set.iter().copied())
                .collect();
            super::open_set::OpenSet::of(unseen.to_vec(), &RejectConfig::default(), &samples)
        }),
    }
}

/// What the report is made from besides the runs.
pub struct CurveContext<'a> {
    /// The data file or folder.
    pub dataset: &'a str,
    /// Demos in the data.
    pub demos: usize,
    /// The seed.
    pub seed: u64,
    /// The protocol's parameters.
    pub protocol: &'a UserDependent,
    /// The learner's configuration.
    pub learner: &'a LearnerConfig,
    /// Perception's configuration.
    pub features: &'a FeatureConfig,
    /// Seconds the runs took.
    pub elapsed_seconds: f64,
    /// The concepts left out of training (empty: every concept taught).
    pub unseen: &'a [String],
}

impl CurveReport {
    /// The report of the runs of [`super::protocols::user_dependent`].
    pub fn new(ctx: &CurveContext<'_>, runs: &[UserDependentRun]) -> Self {
        let mut groups: Vec<String> = runs.iter().map(|r| r.group.clone()).collect();
        groups.sort();
        groups.dedup();
        let per_class = ctx
            .protocol
            .per_class
            .iter()
            .map(|&k| {
                let at_k: Vec<_> = runs.iter().filter(|r| r.k == k).collect();
                curve_point(k, &at_k, ctx.unseen)
            })
            .collect();
        CurveReport {
            dataset: ctx.dataset.to_string(),
            protocol: "user-dependent",
            demos: ctx.demos,
            seed: ctx.seed,
            repeats: ctx.protocol.repeats,
            pool_speeds: ctx.protocol.pool_speeds,
            groups,
            rules: ctx.learner.rules.name().to_string(),
            per_class,
            learner: ctx.learner.clone(),
            features: ctx.features.clone(),
            elapsed_seconds: ctx.elapsed_seconds,
        }
    }

    /// The report as Markdown.
    pub fn markdown(&self) -> String {
        let mut s = String::new();
        let pct = |m: &MeanStd| format!("{:.2} ± {:.2}", 100.0 * m.mean, 100.0 * m.std);
        let _ = writeln!(
            s,
            "# User-dependent evaluation of {}\n",
            md_text(&self.dataset)
        );
        let _ = writeln!(
            s,
            "The $1 study's protocol: for each {} and each k, k demos of every label drawn at random (seed {}) \
             are taught in a random order by the oracle teacher (yes/no only), and one other demo of every label \
             is recalled; {} draws per group and k, {} groups. Accuracy is the mean ± standard deviation over \
             groups and draws. Learner rules: `{}`. {:.1} s.\n",
            if self.pool_speeds { "subject (speeds pooled)" } else { "subject and drawing speed" },
            self.seed,
            self.repeats,
            self.groups.len(),
            self.rules,
            self.elapsed_seconds
        );
        let _ = writeln!(
            s,
            "| k | learner % | batch HMM % | DTW 1-NN % | $1 % | punishments / demo | known: 1st half | known: 2nd half | first guess right (known) | WM | LTM |"
        );
        let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|---|");
        for p in &self.per_class {
            let b = |f: fn(&CurveBaselines) -> &Baseline| {
                p.baselines
                    .as_ref()
                    .map_or("–".to_string(), |bs| pct(&f(bs).accuracy))
            };
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {:.3} | {:.3} | {:.3} | {:.3} | {:.1} | {:.1} |",
                p.k,
                pct(&p.accuracy),
                b(|b| &b.batch_hmm),
                b(|b| &b.dtw_1nn),
                b(|b| &b.dollar1),
                p.punishments_per_demo,
                p.punishments_known.first_half,
                p.punishments_known.second_half,
                p.first_reward_known.all,
                p.wm_size.mean,
                p.ltm_size.mean
            );
        }
        let _ = writeln!(
            s,
            "\n\"known\": demos of a concept already taught in the run (a new concept's first demo costs one \
             punishment per concept known, by Figure 3's design).\n\n## Accuracy per group (%)\n"
        );
        let ks: Vec<String> = self
            .per_class
            .iter()
            .map(|p| format!("k = {}", p.k))
            .collect();
        let _ = writeln!(s, "| group | {} |", ks.join(" | "));
        let _ = writeln!(s, "|---|{}", "---|".repeat(ks.len()));
        for g in &self.groups {
            let cells: Vec<String> = self
                .per_class
                .iter()
                .map(|p| {
                    p.accuracy_per_group
                        .get(g)
                        .map_or("–".into(), |a| format!("{:.1}", 100.0 * a))
                })
                .collect();
            let _ = writeln!(s, "| {g} | {} |", cells.join(" | "));
        }
        for p in &self.per_class {
            if let Some(o) = &p.open_set {
                let _ = write!(
                    s,
                    "\nk = {}:\n\n{}",
                    p.k,
                    o.markdown()
                        .replace("`open_set.svg`", &format!("`open_set_k{}.svg`", p.k))
                );
            }
        }
        let _ = writeln!(
            s,
            "\n## Figures\n\n- `learning_curve.svg`: accuracy against demos per label, the learner and every baseline\n\
             - `punishments.svg`: the teacher's punishments per demo along training, for each k"
        );
        s
    }
}
