//! The main job's report: `report.json`, `report.md` and its pictures (Figure 8 per concept as SVG; the
//! plant's pictures are drawn by hil-sim itself, see [`plant_picture`]).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::Serialize;

use super::motor::PerformanceReport;
use super::DemoError;
use crate::eval::report::md_text;
use crate::learner::{Memory, ModelKind};
use crate::motor::Pose;
use crate::teach::RecallReport;

/// One concept's line of the memory's summary (Table 1's shape).
#[derive(Clone, Debug, Serialize)]
pub struct ConceptSummary {
    /// The concept.
    pub concept: String,
    /// Its LTM prototypes.
    pub prototypes: usize,
    /// Its WM exemplars.
    pub exemplars: usize,
    /// Demonstrations its models hold.
    pub demos: usize,
}

/// Table 1's data for `memory`: prototypes, exemplars and demos per concept.
pub fn summarise(memory: &Memory) -> Vec<ConceptSummary> {
    memory
        .concepts
        .iter()
        .map(|c| {
            let of = |k| memory.of_kind(k).filter(|m| m.concept == c.id).count();
            ConceptSummary {
                concept: c.name.clone(),
                prototypes: of(ModelKind::Prototype),
                exemplars: of(ModelKind::Exemplar),
                demos: memory
                    .models
                    .iter()
                    .filter(|m| m.concept == c.id)
                    .map(|m| m.demos.len())
                    .sum(),
            }
        })
        .collect()
}

/// What the main job reports.
#[derive(Debug, Serialize)]
pub struct DemoReport {
    /// The data's name.
    pub dataset: String,
    /// The link taught over.
    pub link: String,
    /// The held-out fold.
    pub fold: usize,
    /// Folds.
    pub folds: usize,
    /// The seed.
    pub seed: u64,
    /// Demos taught.
    pub train: usize,
    /// The device's recall of the held-out demos.
    pub recall: RecallReport,
    /// Fraction of test demos that the device and the host's own recall give the same concept.
    pub device_host_agreement: f64,
    /// The host's recall accuracy from the same memory.
    pub host_accuracy: f64,
    /// Concepts at the end.
    pub concepts: usize,
    /// WM exemplars at the end.
    pub wm_size: usize,
    /// LTM prototypes at the end.
    pub ltm_size: usize,
    /// Per concept: prototypes, exemplars, demos.
    pub memory: Vec<ConceptSummary>,
    /// hil-sim's speed-up during the run.
    pub speed: f64,
    /// Per concept: babbling, its program, the performance and what the device recognised in it.
    pub performances: Vec<PerformanceReport>,
    /// Performances the device recognised as their concept.
    pub performances_recognised: usize,
    /// Robot time of babbling and practice, all concepts, seconds.
    pub robot_seconds: f64,
    /// Pictures of the plant (hil-sim's), relative to the report: at rest, then mid-gesture per concept.
    pub plant_pictures: Vec<(String, String)>,
    /// Wall time of the run, seconds.
    pub elapsed_seconds: f64,
}

/// A concept's name as part of a file name any file system takes, one name per concept: ASCII letters,
/// digits, `-` and `_` are kept, every other byte is `~` and two hex digits.
fn file_part(concept: &str) -> String {
    let mut s = String::new();
    for b in concept.bytes() {
        if b.is_ascii_alphanumeric() || b == b'-' || b == b'_' {
            s.push(b as char);
        } else {
            s.push_str(&format!("~{b:02x}"));
        }
    }
    s
}

/// The Figure 8 file of a performed concept.
pub fn figure_name(concept: &str) -> String {
    format!("figure8-{}.svg", file_part(concept))
}

/// The file of the plant drawn mid-gesture for a performed concept.
pub fn plant_name(concept: &str) -> String {
    format!("plant-mid-{}.svg", file_part(concept))
}

/// The plant at rest.
pub const PLANT_REST: &str = "plant-rest.svg";

/// Has `hil_sim` draw the plant settled under `pose` (`hil-sim --plant-svg - --pose`: the host never
/// reads the plant's geometry itself) and writes it to `path` atomically.
pub fn plant_picture(hil_sim: &Path, pose: &Pose, path: &Path) -> Result<(), DemoError> {
    let pose: Vec<String> = pose.iter().map(|p| p.to_string()).collect();
    let out = std::process::Command::new(hil_sim)
        .args(["--plant-svg", "-", "--pose"])
        .arg(pose.join(","))
        .output()
        .map_err(|source| DemoError::Io {
            what: "running hil-sim --plant-svg for",
            path: path.to_path_buf(),
            source,
        })?;
    if !out.status.success() {
        return Err(DemoError::Picture {
            path: path.to_path_buf(),
            why: String::from_utf8_lossy(&out.stderr).trim().to_string(),
        });
    }
    crate::fsutil::write_atomic(path, &out.stdout).map_err(|source| DemoError::Io {
        what: "writing",
        path: path.to_path_buf(),
        source,
    })
}

impl DemoReport {
    /// Writes `report.json`, `report.md` and the Figure 8 SVGs into `dir`.
    pub fn write(&self, dir: &Path) -> Result<(), DemoError> {
        let write = |path: PathBuf, bytes: &[u8]| {
            crate::fsutil::write_atomic(&path, bytes).map_err(|source| DemoError::Io {
                what: "writing",
                path,
                source,
            })
        };
        for p in &self.performances {
            write(dir.join(figure_name(&p.concept)), p.figure().as_bytes())?;
        }
        let json = serde_json::to_vec_pretty(self).expect("a report serialises");
        write(dir.join("report.json"), &json)?;
        write(dir.join("report.md"), self.markdown().as_bytes())
    }

    /// The report as Markdown.
    pub fn markdown(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "# The whole loop through the emulated controller\n\n\
             Data {}, fold {} of {} (seed {}): {} demos taught over {} with the oracle teacher, {} held out and \
             recognised by the device on its own; then every concept babbled through the plant and its camera \
             (hil-sim at {}× real time), performed open loop, and the performance recognised by the device. \
             {:.1} s of wall time in all.\n",
            md_text(&self.dataset),
            self.fold,
            self.folds,
            self.seed,
            self.train,
            self.link,
            self.recall.demos,
            self.speed,
            self.elapsed_seconds
        );
        let _ = writeln!(
            s,
            "## Recall of the held-out demos\n\n| | value |\n|---|---|"
        );
        let _ = writeln!(
            s,
            "| device recall accuracy | {:.2} % |\n| host recall accuracy (same memory) | {:.2} % |\n\
             | device and host recognise the same concept | {:.2} % |\n| concepts / WM / LTM | {} / {} / {} |\n",
            100.0 * self.recall.accuracy,
            100.0 * self.host_accuracy,
            100.0 * self.device_host_agreement,
            self.concepts,
            self.wm_size,
            self.ltm_size
        );
        let _ = writeln!(
            s,
            "## Table 1: the memory per concept\n\n| concept | LTM prototypes | WM exemplars | demos |\n|---|---|---|---|"
        );
        for c in &self.memory {
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} |",
                md_text(&c.concept),
                c.prototypes,
                c.exemplars,
                c.demos
            );
        }
        let _ = writeln!(
            s,
            "\n## Table 2: accuracy and memory\n\n| device accuracy % | host accuracy % | WM | LTM |\n|---|---|---|---|\n\
             | {:.2} | {:.2} | {} | {} |\n",
            100.0 * self.recall.accuracy,
            100.0 * self.host_accuracy,
            self.wm_size,
            self.ltm_size
        );
        let labels: Vec<String> = self
            .recall
            .confusion
            .labels
            .iter()
            .map(|l| md_text(l))
            .collect();
        let _ = writeln!(
            s,
            "## Table 3: the device's confusion matrix (% of each true concept)\n\n| true \\ recognised | {} |\n|---|{}",
            labels.join(" | "),
            "---|".repeat(labels.len())
        );
        for (c, row) in labels.iter().zip(&self.recall.confusion.percent) {
            let cells: Vec<String> = row.iter().map(|v| format!("{v:.2}")).collect();
            let _ = writeln!(s, "| {c} | {} |", cells.join(" | "));
        }
        let _ = writeln!(
            s,
            "\n## The robot performs\n\n{} of {} performances recognised by the device as their concept; {:.0} s of robot \
             time babbling and practising in all.\n\n\
             | concept | rms_error_fraction | device recognises | host recognises | robot s babbling | robot s practice | goals reached | program | wall s |\n\
             |---|---|---|---|---|---|---|---|---|",
            self.performances_recognised,
            self.performances.len(),
            self.robot_seconds
        );
        let name = |n: &Option<String>| n.as_deref().map_or("nothing".into(), md_text);
        for p in &self.performances {
            let _ = writeln!(
                s,
                "| {} | {:.4} | {} | {} | {:.0} | {:.0} | {}/{} | {} keyframes in {:.1} s | {:.1} |",
                md_text(&p.concept),
                p.rms_error_fraction,
                name(&p.recognized_as),
                name(&p.host_recognized_as),
                p.robot_seconds_babbling,
                p.robot_seconds_practice,
                p.goals_reached,
                p.goals,
                p.keyframes,
                p.program_seconds,
                p.wall_seconds
            );
        }
        let _ = writeln!(
            s,
            "\n## Figure 8: target (blue) against performed path (red)\n"
        );
        for p in &self.performances {
            let _ = writeln!(s, "![{}]({})", md_text(&p.concept), figure_name(&p.concept));
        }
        let _ = writeln!(s, "\n## The plant (drawn by hil-sim)\n");
        for (what, file) in &self.plant_pictures {
            let _ = writeln!(s, "![{}]({file})", md_text(what));
        }
        s
    }
}
