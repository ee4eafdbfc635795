//! The evaluation report: `report.json`, `report.md` (Tables 1–3) and, through [`super::plots`], the SVGs.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use serde::Serialize;

use super::FoldResult;
use crate::data::FeatureConfig;
use crate::learner::LearnerConfig;

/// Mean and sample standard deviation.
#[derive(Clone, Debug, Serialize)]
pub struct MeanStd {
    /// Mean.
    pub mean: f64,
    /// Sample standard deviation (n − 1); 0 for one value.
    pub std: f64,
}

impl MeanStd {
    /// Of `v`.
    pub fn of(v: &[f64]) -> Self {
        let n = v.len() as f64;
        let mean = v.iter().sum::<f64>() / n.max(1.0);
        let var = if v.len() > 1 {
            v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)
        } else {
            0.0
        };
        MeanStd {
            mean,
            std: var.sqrt(),
        }
    }
}

/// Accuracy over folds.
#[derive(Clone, Debug, Serialize)]
pub struct Accuracy {
    /// Mean over folds.
    pub mean: f64,
    /// Sample standard deviation over folds.
    pub std: f64,
    /// Per fold.
    pub per_fold: Vec<f64>,
}

/// The average confusion matrix in percent.
#[derive(Clone, Debug, Serialize)]
pub struct Confusion {
    /// Concepts: rows (true) and columns (recognised).
    pub labels: Vec<String>,
    /// Each row in percent of its demos, averaged over folds.
    pub percent: Vec<Vec<f64>>,
}

/// The teacher's side.
#[derive(Clone, Debug, Serialize)]
pub struct TeacherStats {
    /// Punishments per training demo, mean over folds.
    pub punishments_per_demo: f64,
    /// First reinforcement (+1, −1, 0 when memory was empty) per demo position, mean over folds.
    pub first_reinforcement: Vec<f64>,
}

/// A baseline's accuracy.
#[derive(Clone, Debug, Serialize)]
pub struct Baseline {
    /// Over folds.
    pub accuracy: MeanStd,
}

/// Both baselines.
#[derive(Clone, Debug, Serialize)]
pub struct Baselines {
    /// One HMM per label, batch-trained.
    pub batch_hmm: Baseline,
    /// DTW 1-nearest-neighbour.
    pub dtw_1nn: Baseline,
}

/// Accuracy's spread over presentation orders.
#[derive(Clone, Debug, Serialize)]
pub struct OrderSpread {
    /// Mean accuracy (over folds) of each order; the first is the main run.
    pub accuracy_per_order: Vec<f64>,
    /// Over orders.
    pub mean: f64,
    /// Over orders.
    pub std: f64,
    /// Lowest.
    pub min: f64,
    /// Highest.
    pub max: f64,
}

/// The same evaluation with an erring teacher.
#[derive(Clone, Debug, Serialize)]
pub struct TeacherErrorRun {
    /// Probability of each judgment being flipped.
    pub p: f64,
    /// Accuracy over folds.
    pub accuracy: MeanStd,
    /// Change against the main run (fraction).
    pub accuracy_change: f64,
    /// WM size over folds.
    pub wm_size: MeanStd,
    /// LTM size over folds.
    pub ltm_size: MeanStd,
    /// Concepts made, mean over folds.
    pub concepts: f64,
}

/// A prototype's place in the proto-symbol space.
#[derive(Clone, Debug, Serialize)]
pub struct MdsPoint {
    /// Its concept.
    pub concept: String,
    /// First principal coordinate.
    pub x: f64,
    /// Second principal coordinate.
    pub y: f64,
}

/// Everything `eval` reports.
#[derive(Clone, Debug, Serialize)]
pub struct Report {
    /// The data file or folder.
    pub dataset: String,
    /// Number of demos.
    pub demos: usize,
    /// Number of folds.
    pub folds: usize,
    /// The seed.
    pub seed: u64,
    /// Recall accuracy on the test folds.
    pub accuracy: Accuracy,
    /// Final WM size.
    pub wm_size: MeanStd,
    /// Final LTM size.
    pub ltm_size: MeanStd,
    /// Table 1: LTM prototypes per concept, per fold.
    pub prototypes_per_concept: Vec<BTreeMap<String, usize>>,
    /// Table 3.
    pub confusion: Confusion,
    /// Figure 5's data.
    pub teacher: TeacherStats,
    /// Baselines told the labels.
    pub baselines: Option<Baselines>,
    /// Figure 6's data: WM and LTM size after each demo, mean over folds.
    pub memory_trace: BTreeMap<String, Vec<f64>>,
    /// Figure 7's data: the last fold's LTM prototypes by classical MDS of their symmetric distances.
    pub proto_symbol_space: Vec<MdsPoint>,
    /// Spread over presentation orders (with `--orders N > 1`).
    pub orders: Option<OrderSpread>,
    /// With `--teacher-error P`.
    pub teacher_error: Option<TeacherErrorRun>,
    /// With `--unseen-concepts K`: rejection of the concepts never taught, false rejection of the taught.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub open_set: Option<super::open_set::OpenSet>,
    /// The learner's configuration.
    pub learner: LearnerConfig,
    /// Perception's configuration.
    pub features: FeatureConfig,
    /// Wall-clock seconds of the whole evaluation.
    pub elapsed_seconds: f64,
}

/// Mean over folds, position by position (folds may differ in length by one).
pub fn mean_by_position<T: Copy + Into<f64>>(series: &[&[T]]) -> Vec<f64> {
    let len = series.iter().map(|s| s.len()).max().unwrap_or(0);
    (0..len)
        .map(|i| {
            let v: Vec<f64> = series
                .iter()
                .filter_map(|s| s.get(i).map(|&x| x.into()))
                .collect();
            v.iter().sum::<f64>() / v.len() as f64
        })
        .collect()
}

/// Table 3: each fold's rows in percent of their test demos, averaged over the folds that have such demos.
pub fn average_confusion(labels: Vec<String>, folds: &[FoldResult]) -> Confusion {
    let n = labels.len();
    let mut percent = vec![vec![0.0; n]; n];
    for (r, row) in percent.iter_mut().enumerate() {
        let with_row: Vec<&FoldResult> =
            folds.iter().filter(|f| f.test_per_concept[r] > 0).collect();
        for f in &with_row {
            for (c, v) in row.iter_mut().enumerate() {
                *v += 100.0 * f.confusion[r][c] as f64 / f.test_per_concept[r] as f64;
            }
        }
        row.iter_mut()
            .for_each(|v| *v /= with_row.len().max(1) as f64);
    }
    Confusion { labels, percent }
}

/// A label or file name as Markdown text: characters that Markdown or a table would read as syntax are
/// escaped, line breaks become spaces, so a label such as `a|b` or `<b>` stays one cell of plain text.
pub fn md_text(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '\\' | '`' | '*' | '_' | '[' | ']' | '<' | '>' | '|' | '#' | '!' | '~' | '&' => {
                out.push('\\');
                out.push(c);
            }
            '\n' | '\r' => out.push(' '),
            c => out.push(c),
        }
    }
    out
}

impl Report {
    /// The report as Markdown: the paper's Tables 1–3 and the rest.
    pub fn markdown(&self) -> String {
        let mut s = String::new();
        let pct = |v: f64| format!("{:.2}", 100.0 * v);
        let _ = writeln!(s, "# Evaluation of {}\n", md_text(&self.dataset));
        let _ = writeln!(
            s,
            "{} demos, {}-fold cross-validation, seed {}; learning with the oracle teacher in a seeded random order, \
             recall on the test fold without it. Learner rules: `{}`. {:.1} s.\n",
            self.demos,
            self.folds,
            self.seed,
            self.learner.rules.name(),
            self.elapsed_seconds
        );
        let _ = writeln!(s, "## Table 1: LTM prototypes per concept\n");
        let labels = &self.confusion.labels;
        let concepts: Vec<String> = labels.iter().map(|c| md_text(c)).collect();
        let _ = writeln!(s, "| fold | {} | total |", concepts.join(" | "));
        let _ = writeln!(s, "|---|{}---|", "---|".repeat(concepts.len()));
        for (i, f) in self.prototypes_per_concept.iter().enumerate() {
            let cells: Vec<String> = labels
                .iter()
                .map(|c| f.get(c).copied().unwrap_or(0).to_string())
                .collect();
            let _ = writeln!(
                s,
                "| {} | {} | {} |",
                i + 1,
                cells.join(" | "),
                f.values().sum::<usize>()
            );
        }
        let _ = writeln!(s, "\n## Table 2: accuracy and memory\n");
        let _ = writeln!(
            s,
            "| accuracy mean % | std % | WM mean | WM std | LTM mean | LTM std |"
        );
        let _ = writeln!(s, "|---|---|---|---|---|---|");
        let _ = writeln!(
            s,
            "| {} | {} | {:.2} | {:.2} | {:.2} | {:.2} |",
            pct(self.accuracy.mean),
            pct(self.accuracy.std),
            self.wm_size.mean,
            self.wm_size.std,
            self.ltm_size.mean,
            self.ltm_size.std
        );
        let per_fold: Vec<String> = self.accuracy.per_fold.iter().map(|a| pct(*a)).collect();
        let _ = writeln!(s, "\nPer fold (%): {}.", per_fold.join(", "));
        let _ = writeln!(
            s,
            "Punishments per training demo: {:.3}.",
            self.teacher.punishments_per_demo
        );
        let _ = writeln!(
            s,
            "\n## Table 3: average confusion matrix (% of each true concept)\n"
        );
        let _ = writeln!(s, "| true \\ recognised | {} |", concepts.join(" | "));
        let _ = writeln!(s, "|---|{}", "---|".repeat(concepts.len()));
        for (c, row) in concepts.iter().zip(&self.confusion.percent) {
            let cells: Vec<String> = row.iter().map(|v| format!("{v:.2}")).collect();
            let _ = writeln!(s, "| {c} | {} |", cells.join(" | "));
        }
        if let Some(b) = &self.baselines {
            let _ = writeln!(s, "\n## Baselines told the labels (same folds)\n");
            let _ = writeln!(s, "| method | accuracy mean % | std % |\n|---|---|---|");
            let _ = writeln!(
                s,
                "| concept learner (oracle teacher) | {} | {} |",
                pct(self.accuracy.mean),
                pct(self.accuracy.std)
            );
            let _ = writeln!(
                s,
                "| batch HMM per label | {} | {} |",
                pct(b.batch_hmm.accuracy.mean),
                pct(b.batch_hmm.accuracy.std)
            );
            let _ = writeln!(
                s,
                "| DTW 1-NN | {} | {} |",
                pct(b.dtw_1nn.accuracy.mean),
                pct(b.dtw_1nn.accuracy.std)
            );
        }
        if let Some(o) = &self.orders {
            let v: Vec<String> = o.accuracy_per_order.iter().map(|a| pct(*a)).collect();
            let _ = writeln!(
                s,
                "\n## Presentation orders\n\n{} orders: accuracy mean {} %, std {} %, min {} %, max {} % ({}).",
                o.accuracy_per_order.len(),
                pct(o.mean),
                pct(o.std),
                pct(o.min),
                pct(o.max),
                v.join(", ")
            );
        }
        if let Some(t) = &self.teacher_error {
            let _ = writeln!(
                s,
                "\n## Erring teacher\n\nWith each judgment flipped with probability {}: accuracy {} % (std {} %, change {:+.2} points), \
                 WM {:.1}, LTM {:.1}, {:.1} concepts per fold.",
                t.p,
                pct(t.accuracy.mean),
                pct(t.accuracy.std),
                100.0 * t.accuracy_change,
                t.wm_size.mean,
                t.ltm_size.mean,
                t.concepts
            );
        }
        if let Some(o) = &self.open_set {
            let _ = write!(s, "\n{}", o.markdown());
        }
        let _ = writeln!(
            s,
            "\n## Figures\n\n- `first_reinforcement.svg` (Figure 5)\n- `memory.svg` (Figure 6)\n- `proto_symbols.svg` (Figure 7)\n- `confusion.svg`{}",
            if self.open_set.is_some() { "\n- `open_set.svg` (rejection's trade-off)" } else { "" }
        );
        s
    }
}
