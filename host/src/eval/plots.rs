//! The report's SVG figures (plotters, SVG backend only).

use std::path::Path;

use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::open_set::OpenSet;
use super::report::{Confusion, MdsPoint};

/// What drawing a figure fails with (plotters' errors, boxed: its backend's and its own).
pub type PlotError = Box<dyn std::error::Error + Send + Sync>;
/// A figure drawn, or why not.
pub type PlotResult = Result<(), PlotError>;

/// Moving average over a window of `w` (centred; shorter at the ends).
pub fn smooth(v: &[f64], w: usize) -> Vec<f64> {
    let half = w / 2;
    (0..v.len())
        .map(|i| {
            let lo = i.saturating_sub(half);
            let hi = (i + w - half).min(v.len());
            v[lo..hi].iter().sum::<f64>() / (hi - lo) as f64
        })
        .collect()
}

/// Figure 5: the teacher's first reinforcement per demo, smoothed over 10.
pub fn reinforcement(path: &Path, first: &[f64]) -> PlotResult {
    // Drawn into memory, then written atomically (never through a link at the path).
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (720, 400)).into_drawing_area();
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                "First reinforcement per demonstration (smoothed over 10)",
                ("sans-serif", 18),
            )
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(44)
            .build_cartesian_2d(0f64..first.len().max(1) as f64, -1.05f64..1.05f64)?;
        chart
            .configure_mesh()
            .x_desc("demonstration")
            .y_desc("reinforcement")
            .draw()?;
        let s = smooth(first, 10);
        chart.draw_series(LineSeries::new(
            s.iter().enumerate().map(|(i, v)| (i as f64 + 1.0, *v)),
            BLUE.stroke_width(2),
        ))?;
        root.present()?;
    }
    crate::fsutil::write_atomic(path, svg.as_bytes())?;
    Ok(())
}

/// Figure 6: WM and LTM size over the demos.
pub fn memory(path: &Path, wm: &[f64], ltm: &[f64]) -> PlotResult {
    // Drawn into memory, then written atomically (never through a link at the path).
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (720, 400)).into_drawing_area();
        root.fill(&WHITE)?;
        let top = wm.iter().chain(ltm).cloned().fold(1.0, f64::max) * 1.1;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                "Memory load: WM exemplars and LTM prototypes",
                ("sans-serif", 18),
            )
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(44)
            .build_cartesian_2d(0f64..wm.len().max(1) as f64, 0f64..top)?;
        chart
            .configure_mesh()
            .x_desc("demonstration")
            .y_desc("models")
            .draw()?;
        for (series, colour, name) in [(wm, RED, "WM"), (ltm, BLUE, "LTM")] {
            chart
                .draw_series(LineSeries::new(
                    series.iter().enumerate().map(|(i, v)| (i as f64 + 1.0, *v)),
                    colour.stroke_width(2),
                ))?
                .label(name)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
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

const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

/// Figure 7: the proto-symbol space, one labelled point per LTM prototype.
pub fn proto_symbols(path: &Path, points: &[MdsPoint], concepts: &[String]) -> PlotResult {
    // Drawn into memory, then written atomically (never through a link at the path).
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (640, 560)).into_drawing_area();
        root.fill(&WHITE)?;
        let span = |f: fn(&MdsPoint) -> f64| {
            let (lo, hi) = points
                .iter()
                .map(f)
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                    (a.min(v), b.max(v))
                });
            if lo.is_finite() {
                let pad = ((hi - lo) * 0.15).max(1e-3);
                (lo - pad)..(hi + pad)
            } else {
                -1.0..1.0
            }
        };
        let mut chart = ChartBuilder::on(&root)
            .caption(
                "Proto-symbol space of the LTM prototypes (classical MDS)",
                ("sans-serif", 18),
            )
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(44)
            .build_cartesian_2d(span(|p| p.x), span(|p| p.y))?;
        chart
            .configure_mesh()
            .x_desc("first principal coordinate")
            .y_desc("second principal coordinate")
            .draw()?;
        for (ci, c) in concepts.iter().enumerate() {
            let colour = PALETTE[ci % PALETTE.len()];
            let pts: Vec<(f64, f64)> = points
                .iter()
                .filter(|p| &p.concept == c)
                .map(|p| (p.x, p.y))
                .collect();
            if pts.is_empty() {
                continue;
            }
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 6, colour.filled())))?
                .label(c.as_str())
                .legend(move |(x, y)| Circle::new((x + 10, y), 5, colour.filled()));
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

/// The average confusion matrix as a heat map with the percentages written in.
pub fn confusion(path: &Path, c: &Confusion) -> PlotResult {
    let n = c.labels.len();
    // Drawn into memory, then written atomically (never through a link at the path).
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (160 + 90 * n as u32, 120 + 60 * n as u32))
            .into_drawing_area();
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                "Average confusion matrix (% of each true concept)",
                ("sans-serif", 18),
            )
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(100)
            .build_cartesian_2d(
                (0..n.max(2) - 1).into_segmented(),
                (0..n.max(2) - 1).into_segmented(),
            )?;
        // A segmented 0..n-1 has n cells. Rows run top to bottom in label order: row r sits at y = n - 1 - r.
        let name = |v: &SegmentValue<usize>, flip: bool| match v {
            SegmentValue::CenterOf(i) if *i < n => {
                c.labels[if flip { n - 1 - i } else { *i }].clone()
            }
            _ => String::new(),
        };
        chart
            .configure_mesh()
            .disable_mesh()
            .x_labels(n)
            .y_labels(n)
            .x_label_formatter(&|v| name(v, false))
            .y_label_formatter(&|v| name(v, true))
            .x_desc("recognised")
            .y_desc("true")
            .draw()?;
        for (r, row) in c.percent.iter().enumerate() {
            let y = n - 1 - r;
            for (col, v) in row.iter().enumerate() {
                let shade = (255.0 * (1.0 - v / 100.0)) as u8;
                let cell = [
                    (SegmentValue::Exact(col), SegmentValue::Exact(y)),
                    (SegmentValue::Exact(col + 1), SegmentValue::Exact(y + 1)),
                ];
                chart.draw_series(std::iter::once(Rectangle::new(
                    cell,
                    RGBColor(shade, shade, 255).filled(),
                )))?;
                let ink = if *v > 50.0 { WHITE } else { BLACK };
                let style = ("sans-serif", 14)
                    .into_font()
                    .color(&ink)
                    .pos(Pos::new(HPos::Center, VPos::Center));
                chart.draw_series(std::iter::once(Text::new(
                    format!("{v:.1}"),
                    (SegmentValue::CenterOf(col), SegmentValue::CenterOf(y)),
                    style,
                )))?;
            }
        }
        root.present()?;
    }
    crate::fsutil::write_atomic(path, svg.as_bytes())?;
    Ok(())
}

/// `open_set.svg`: unseen demos rejected against taught demos falsely rejected as every threshold moves,
/// the calibrated thresholds marked.
pub fn open_set(path: &Path, o: &OpenSet) -> PlotResult {
    // Drawn into memory, then written atomically (never through a link at the path).
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (560, 480)).into_drawing_area();
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                "Rejection: unseen concepts against taught ones",
                ("sans-serif", 18),
            )
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(0f64..100f64, 0f64..100f64)?;
        chart
            .configure_mesh()
            .x_desc("taught demos falsely rejected (%)")
            .y_desc("unseen demos rejected (%)")
            .draw()?;
        chart
            .draw_series(LineSeries::new(
                o.trade_off
                    .iter()
                    .map(|t| (100.0 * t.taught_rejected, 100.0 * t.unseen_rejected)),
                BLUE.stroke_width(2),
            ))?
            .label("every threshold shifted")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], BLUE.stroke_width(2)));
        chart
            .draw_series(std::iter::once(Circle::new(
                (100.0 * o.taught_rejected, 100.0 * o.unseen_rejected),
                5,
                RED.filled(),
            )))?
            .label(format!(
                "calibrated: {:.1} % unseen, {:.1} % taught rejected",
                100.0 * o.unseen_rejected,
                100.0 * o.taught_rejected
            ))
            .legend(|(x, y)| Circle::new((x + 8, y), 4, RED.filled()));
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
        root.present()?;
    }
    crate::fsutil::write_atomic(path, svg.as_bytes())?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn smoothing_averages_a_centred_window() {
        let v = [1.0, -1.0, 1.0, -1.0, 1.0, 1.0];
        let s = smooth(&v, 2);
        assert_eq!((s[0], s[1], s[5]), (1.0, 0.0, 1.0));
        assert_eq!(smooth(&v, 3)[1], 1.0 / 3.0);
        assert_eq!(smooth(&v, 1), v.to_vec());
    }
}
