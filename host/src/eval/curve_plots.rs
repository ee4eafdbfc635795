//! The user-dependent report's figures: the learning curve and the punishments along training.

use std::path::Path;

use plotters::prelude::*;

use super::curve::{CurveBaselines, CurveReport};
use super::plots::{smooth, PlotResult};
use super::report::MeanStd;

const COLOURS: [RGBColor; 4] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
];

/// Accuracy against demos per label: the learner and every baseline, mean with a ±1 std bar.
pub fn learning_curve(path: &Path, r: &CurveReport) -> PlotResult {
    let mut series: Vec<(&str, Vec<(f64, &MeanStd)>)> = vec![(
        "concept learner (yes/no)",
        r.per_class
            .iter()
            .map(|p| (p.k as f64, &p.accuracy))
            .collect(),
    )];
    type Pick = fn(&CurveBaselines) -> &MeanStd;
    let named: [(&str, Pick); 3] = [
        ("batch HMM (labels)", |b| &b.batch_hmm.accuracy),
        ("DTW 1-NN (labels)", |b| &b.dtw_1nn.accuracy),
        ("$1 (labels)", |b| &b.dollar1.accuracy),
    ];
    for (name, f) in named {
        let pts: Option<Vec<(f64, &MeanStd)>> = r
            .per_class
            .iter()
            .map(|p| p.baselines.as_ref().map(|b| (p.k as f64, f(b))))
            .collect();
        if let Some(pts) = pts {
            series.push((name, pts));
        }
    }
    let low = series
        .iter()
        .flat_map(|(_, v)| v.iter().map(|(_, m)| m.mean - m.std))
        .fold(1.0, f64::min);
    let low = ((low * 20.0).floor() / 20.0).clamp(0.0, 0.95);
    let k_max = r.per_class.iter().map(|p| p.k).max().unwrap_or(1) as f64;
    // Drawn into memory, then written atomically (never through a link at the path).
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (760, 460)).into_drawing_area();
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                "Recall accuracy against training demos per label",
                ("sans-serif", 18),
            )
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(48)
            .build_cartesian_2d(0.5f64..k_max + 0.5, low..1.005f64)?;
        chart
            .configure_mesh()
            .x_labels(k_max as usize + 1)
            .x_label_formatter(&|v| format!("{v:.0}"))
            .x_desc("training demos per label (k)")
            .y_desc("accuracy")
            .draw()?;
        for (i, (name, pts)) in series.iter().enumerate() {
            let c = COLOURS[i % COLOURS.len()];
            // Each line is nudged sideways a little so that equal points and their bars stay visible.
            let dx = (i as f64 - 1.5) * 0.06;
            chart
                .draw_series(LineSeries::new(
                    pts.iter().map(|(k, m)| (k + dx, m.mean)),
                    c.stroke_width(2),
                ))?
                .label(*name)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                });
            chart.draw_series(pts.iter().map(|(k, m)| {
                PathElement::new(
                    vec![
                        (k + dx, (m.mean - m.std).max(low)),
                        (k + dx, (m.mean + m.std).min(1.005)),
                    ],
                    c.stroke_width(1),
                )
            }))?;
            chart.draw_series(
                pts.iter()
                    .map(|(k, m)| Circle::new((k + dx, m.mean), 3, c.filled())),
            )?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .border_style(BLACK)
            .background_style(WHITE)
            .draw()?;
        root.present()?;
    }
    crate::fsutil::write_atomic(path, svg.as_bytes())?;
    Ok(())
}

/// The teacher's punishments per demo along training (demos of concepts already taught; smoothed over
/// one round of the labels), one line per `k`.
pub fn punishments(path: &Path, r: &CurveReport) -> PlotResult {
    let labels = r
        .per_class
        .first()
        .map_or(1, |p| p.punishments_along_training.len() / p.k.max(1))
        .max(1);
    let lines: Vec<(usize, Vec<(f64, f64)>)> = r
        .per_class
        .iter()
        .map(|p| {
            let known: Vec<(usize, f64)> = p
                .punishments_along_training_known
                .iter()
                .enumerate()
                .filter_map(|(i, v)| v.map(|v| (i, v)))
                .collect();
            let values: Vec<f64> = known.iter().map(|(_, v)| *v).collect();
            let sm = smooth(&values, labels);
            (
                p.k,
                known
                    .iter()
                    .zip(sm)
                    .map(|((i, _), v)| (*i as f64 + 1.0, v))
                    .collect(),
            )
        })
        .collect();
    let x_max = lines
        .iter()
        .flat_map(|(_, v)| v.iter().map(|p| p.0))
        .fold(1.0, f64::max);
    let y_max = lines
        .iter()
        .flat_map(|(_, v)| v.iter().map(|p| p.1))
        .fold(0.1, f64::max)
        * 1.1;
    // Drawn into memory, then written atomically (never through a link at the path).
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (760, 420)).into_drawing_area();
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                "Punishments per demo of an already-taught concept, along training",
                ("sans-serif", 18),
            )
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(48)
            .build_cartesian_2d(0f64..x_max, 0f64..y_max)?;
        chart
            .configure_mesh()
            .x_label_formatter(&|v| format!("{v:.0}"))
            .x_desc("training demo")
            .y_desc("punishments")
            .draw()?;
        let palette = [BLUE, RED, GREEN, MAGENTA, CYAN, BLACK];
        for (i, (k, pts)) in lines.into_iter().enumerate() {
            let c = palette[i % palette.len()];
            chart
                .draw_series(LineSeries::new(pts, c.stroke_width(2)))?
                .label(format!("k = {k}"))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .border_style(BLACK)
            .background_style(WHITE)
            .draw()?;
        root.present()?;
    }
    crate::fsutil::write_atomic(path, svg.as_bytes())?;
    Ok(())
}
