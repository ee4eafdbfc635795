//! Writes evaluation reports apart from computing them: `report.json`, `report.md` and the figures of the
//! k-fold report ([`write_report`]) and of the user-dependent learning curve ([`CurveReport::write`]).

use std::path::{Path, PathBuf};

use super::curve::CurveReport;
use super::curve_plots;
use super::plots;
use super::report::Report;

/// Why the report's files could not be written.
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    /// A file or the folder could not be written.
    #[error("writing {}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// A figure could not be drawn.
    #[error("drawing {}", path.display())]
    Plot {
        /// The figure's file.
        path: PathBuf,
        /// Why.
        #[source]
        source: plots::PlotError,
    },
}

/// The files [`write_report`] writes into its folder (a command claims them before the work).
/// `open_set.svg` is written only by an open-set run (`--unseen-concepts`).
pub const REPORT_FILES: [&str; 7] = [
    "report.json",
    "report.md",
    "first_reinforcement.svg",
    "memory.svg",
    "proto_symbols.svg",
    "confusion.svg",
    "open_set.svg",
];

/// The files [`CurveReport::write`] writes into its folder.
pub const CURVE_FILES: [&str; 4] = [
    "report.json",
    "report.md",
    "learning_curve.svg",
    "punishments.svg",
];

/// An open-set learning curve's figure at `k` demos per concept, one per k.
pub fn open_set_curve_file(k: usize) -> String {
    format!("open_set_k{k}.svg")
}

/// Every file [`CurveReport::write`] may write for these demos per concept: [`CURVE_FILES`] and, for an
/// open-set run, [`open_set_curve_file`] of every k.
pub fn curve_files(per_class: &[usize]) -> Vec<String> {
    let mut files: Vec<String> = CURVE_FILES.iter().map(|f| f.to_string()).collect();
    files.extend(per_class.iter().map(|&k| open_set_curve_file(k)));
    files
}

/// Makes `dir` ready for a report before any work is done, so that an `--out` naming a file (or a folder
/// that cannot be made) fails at once rather than after the whole evaluation.
pub fn prepare_dir(dir: &Path) -> Result<(), WriteError> {
    std::fs::create_dir_all(dir).map_err(|source| WriteError::Io {
        path: dir.to_path_buf(),
        source,
    })
}

/// Writes `report.json`, `report.md` and the SVG figures (first reinforcement, memory sizes, proto-symbol
/// space, confusion) into `dir`, making it when missing.
pub fn write_report(report: &Report, dir: &Path) -> Result<(), WriteError> {
    let io = |path: PathBuf| move |source| WriteError::Io { path, source };
    std::fs::create_dir_all(dir).map_err(io(dir.to_path_buf()))?;
    let json = serde_json::to_vec_pretty(report).expect("a report serialises");
    let file = dir.join("report.json");
    crate::fsutil::write_atomic(&file, &json).map_err(io(file))?;
    let file = dir.join("report.md");
    crate::fsutil::write_atomic(&file, report.markdown().as_bytes()).map_err(io(file))?;
    let plot = |name: &str, draw: &dyn Fn(&Path) -> plots::PlotResult| {
        let path = dir.join(name);
        draw(&path).map_err(|source| WriteError::Plot { path, source })
    };
    plot("first_reinforcement.svg", &|p| {
        plots::reinforcement(p, &report.teacher.first_reinforcement)
    })?;
    plot("memory.svg", &|p| {
        plots::memory(p, &report.memory_trace["wm"], &report.memory_trace["ltm"])
    })?;
    plot("proto_symbols.svg", &|p| {
        plots::proto_symbols(p, &report.proto_symbol_space, &report.confusion.labels)
    })?;
    if let Some(o) = &report.open_set {
        plot("open_set.svg", &|p| super::plots::open_set(p, o))?;
    }
    plot("confusion.svg", &|p| plots::confusion(p, &report.confusion))
}

impl CurveReport {
    /// Writes `report.json`, `report.md`, `learning_curve.svg` and `punishments.svg` into `dir`.
    pub fn write(&self, dir: &Path) -> Result<(), super::WriteError> {
        let io = |path: &Path| {
            let path = path.to_path_buf();
            move |source| WriteError::Io { path, source }
        };
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let json = serde_json::to_vec_pretty(self).expect("report serialises");
        for (name, bytes) in [
            ("report.json", json),
            ("report.md", self.markdown().into_bytes()),
        ] {
            let p = dir.join(name);
            crate::fsutil::write_atomic(&p, &bytes).map_err(io(&p))?;
        }
        let plot = |path: PathBuf| move |source| WriteError::Plot { path, source };
        let p = dir.join("learning_curve.svg");
        curve_plots::learning_curve(&p, self).map_err(plot(p.clone()))?;
        let p = dir.join("punishments.svg");
        curve_plots::punishments(&p, self).map_err(plot(p.clone()))?;
        for c in &self.per_class {
            if let Some(o) = &c.open_set {
                let p = dir.join(open_set_curve_file(c.k));
                super::plots::open_set(&p, o).map_err(plot(p.clone()))?;
            }
        }
        Ok(())
    }
}
