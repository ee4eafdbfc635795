//! The user-independent protocol's report (leave one subject out): `report.json` and `report.md`.

use super::report::md_text;
use std::fmt::Write as _;
use std::path::Path;

use serde::Serialize;

use super::curve::CurveBaselines;
use super::protocols::SubjectRun;
use super::report::{Baseline, MeanStd};
use crate::data::FeatureConfig;
use crate::learner::LearnerConfig;

/// One held-out subject.
#[derive(Clone, Debug, Serialize)]
pub struct SubjectResult {
    /// Who was left out.
    pub subject: String,
    /// Demos taught (every other subject's).
    pub train: usize,
    /// Demos recalled (all of this subject's).
    pub test: usize,
    /// The learner's recall accuracy.
    pub accuracy: f64,
    /// Punishments per training demo.
    pub punishments_per_demo: f64,
    /// WM exemplars at the end.
    pub wm_size: usize,
    /// LTM prototypes at the end.
    pub ltm_size: usize,
    /// Batch HMM, DTW 1-NN and $1 on the same demos.
    pub baselines: Option<[f64; 3]>,
}

/// `report.json` of the user-independent protocol.
#[derive(Clone, Debug, Serialize)]
pub struct SubjectsReport {
    /// The data file or folder.
    pub dataset: String,
    /// Always `user-independent`.
    pub protocol: &'static str,
    /// The seed.
    pub seed: u64,
    /// The learner's rules.
    pub rules: String,
    /// Accuracy over held-out subjects.
    pub accuracy: MeanStd,
    /// The baselines over held-out subjects.
    pub baselines: Option<CurveBaselines>,
    /// Per held-out subject.
    pub per_subject: Vec<SubjectResult>,
    /// The learner's configuration.
    pub learner: LearnerConfig,
    /// Perception's configuration.
    pub features: FeatureConfig,
    /// Wall-clock seconds.
    pub elapsed_seconds: f64,
}

impl SubjectsReport {
    /// The report of [`super::protocols::user_independent`]'s runs.
    pub fn new(
        dataset: &str,
        seed: u64,
        learner: &LearnerConfig,
        features: &FeatureConfig,
        runs: &[SubjectRun],
        elapsed_seconds: f64,
    ) -> Self {
        let of =
            |f: &dyn Fn(&SubjectRun) -> f64| MeanStd::of(&runs.iter().map(f).collect::<Vec<_>>());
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
        SubjectsReport {
            dataset: dataset.to_string(),
            protocol: "user-independent",
            seed,
            rules: learner.rules.name().to_string(),
            accuracy: of(&|r| r.result.accuracy),
            baselines,
            per_subject: runs
                .iter()
                .map(|r| SubjectResult {
                    subject: r.subject.clone(),
                    train: r.train,
                    test: r.test,
                    accuracy: r.result.accuracy,
                    punishments_per_demo: r
                        .result
                        .steps
                        .iter()
                        .map(|s| s.punishments as f64)
                        .sum::<f64>()
                        / r.result.steps.len().max(1) as f64,
                    wm_size: r.result.wm_size,
                    ltm_size: r.result.ltm_size,
                    baselines: r.result.baselines,
                })
                .collect(),
            learner: learner.clone(),
            features: features.clone(),
            elapsed_seconds,
        }
    }

    /// The files [`write`](Self::write) writes into its folder.
    pub const FILES: [&str; 2] = ["report.json", "report.md"];

    /// Writes `report.json` and `report.md` into `dir`.
    pub fn write(&self, dir: &Path) -> Result<(), super::WriteError> {
        let io = |path: &Path, source: std::io::Error| super::WriteError::Io {
            path: path.to_path_buf(),
            source,
        };
        std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
        let json = serde_json::to_vec_pretty(self).expect("report serialises");
        for (name, bytes) in [
            ("report.json", json),
            ("report.md", self.markdown().into_bytes()),
        ] {
            let p = dir.join(name);
            crate::fsutil::write_atomic(&p, &bytes).map_err(|e| io(&p, e))?;
        }
        Ok(())
    }

    /// The report as Markdown.
    pub fn markdown(&self) -> String {
        let mut s = String::new();
        let pct = |v: f64| format!("{:.2}", 100.0 * v);
        let _ = writeln!(
            s,
            "# User-independent evaluation of {}\n",
            md_text(&self.dataset)
        );
        let _ = writeln!(
            s,
            "Leave one subject out: every other subject's demos are taught in a random order (seed {}) by the \
             oracle teacher, all of the held-out subject's are recalled. Learner rules: `{}`. {:.1} s.\n",
            self.seed, self.rules, self.elapsed_seconds
        );
        let _ = writeln!(
            s,
            "| held out | taught | recalled | learner % | batch HMM % | DTW 1-NN % | $1 % | punishments / demo | WM | LTM |"
        );
        let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|");
        for r in &self.per_subject {
            let b = |i: usize| r.baselines.map_or("–".into(), |b| pct(b[i]));
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {} | {} | {:.3} | {} | {} |",
                md_text(&r.subject),
                r.train,
                r.test,
                pct(r.accuracy),
                b(0),
                b(1),
                b(2),
                r.punishments_per_demo,
                r.wm_size,
                r.ltm_size
            );
        }
        let m = |v: &MeanStd| format!("{} ± {}", pct(v.mean), pct(v.std));
        let b = |f: fn(&CurveBaselines) -> &Baseline| {
            self.baselines
                .as_ref()
                .map_or("–".into(), |bs| m(&f(bs).accuracy))
        };
        let _ = writeln!(
            s,
            "| **mean ± std** | | | {} | {} | {} | {} | | | |",
            m(&self.accuracy),
            b(|b| &b.batch_hmm),
            b(|b| &b.dtw_1nn),
            b(|b| &b.dollar1)
        );
        s
    }
}
