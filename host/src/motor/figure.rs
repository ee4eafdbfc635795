//! The paper's Figure 8: a concept's target path against the performed one, as an SVG.

use crate::data::features::bounds;

/// The target and performed paths as an SVG (the paper's Figure 8).
pub fn paths_svg(title: &str, target: &[[f64; 2]], performed: &[[f64; 2]]) -> String {
    let all: Vec<[f64; 2]> = target.iter().chain(performed).copied().collect();
    let (lo, hi) = bounds(&all);
    let (w, m) = (400.0, 30.0);
    let s = (w - 2.0 * m) / (hi[0] - lo[0]).max(hi[1] - lo[1]).max(1e-9);
    let poly = |p: &[[f64; 2]], colour: &str| {
        let pts: Vec<String> = p
            .iter()
            .map(|q| {
                format!(
                    "{:.1},{:.1}",
                    m + (q[0] - lo[0]) * s,
                    m + (q[1] - lo[1]) * s
                )
            })
            .collect();
        format!(
            r#"<polyline points="{}" fill="none" stroke="{colour}" stroke-width="2"/>"#,
            pts.join(" ")
        )
    };
    // The title is text in XML: a concept named `a<b&c` must not break the picture.
    let title = title
        .replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;");
    format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{w}\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n{}\n{}\n<text x=\"8\" y=\"18\" font-size=\"13\">{title}: target (blue), performed (red)</text>\n</svg>\n",
        poly(target, "#2b6cb0"),
        poly(performed, "#c53030")
    )
}
