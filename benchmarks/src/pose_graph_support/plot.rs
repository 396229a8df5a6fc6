//! A dependency-free SVG plot of a trajectory before and after optimisation (top view).

use std::fmt::Write as _;

use factors::pose_graph::{PoseGraph, PoseValues};

fn xy(values: &PoseValues) -> Vec<(usize, f64, f64)> {
    values
        .iter()
        .map(|(&id, p)| {
            let s = p.translation();
            (id, s[0], s[1])
        })
        .collect()
}

/// An SVG with two panels, initial (left) and optimised (right): edges as thin grey lines,
/// the trajectory (consecutive ids) in colour. 3-D graphs are shown from the top (x, y).
pub fn trajectory_svg(
    graph: &PoseGraph,
    initial: &PoseValues,
    solution: &PoseValues,
    title: &str,
) -> String {
    let panel = 480.0;
    let margin = 20.0;
    let mut svg = String::new();
    let width = 2.0 * panel + 3.0 * margin;
    let height = panel + 2.0 * margin + 20.0;
    let _ = writeln!(
        svg,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" viewBox="0 0 {width} {height}">"#
    );
    let _ = writeln!(svg, r#"<rect width="100%" height="100%" fill="white"/>"#);
    let escaped = title.replace('&', "&amp;").replace('<', "&lt;");
    let _ = writeln!(
        svg,
        r#"<text x="{margin}" y="16" font-family="sans-serif" font-size="14">{escaped}</text>"#
    );
    for (k, (values, label, colour)) in [
        (initial, "initial", "#d62728"),
        (solution, "optimised", "#1f77b4"),
    ]
    .into_iter()
    .enumerate()
    {
        let pts = xy(values);
        let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for &(_, x, y) in &pts {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
        let span = (x1 - x0).max(y1 - y0).max(1e-9);
        let ox = margin + k as f64 * (panel + margin);
        let oy = margin + 20.0;
        let map = |x: f64, y: f64| {
            (
                ox + (x - x0) / span * panel,
                oy + panel - (y - y0) / span * panel,
            )
        };
        let _ = writeln!(
            svg,
            r##"<rect x="{ox}" y="{oy}" width="{panel}" height="{panel}" fill="none" stroke="#ccc"/>"##
        );
        let _ = writeln!(
            svg,
            r#"<text x="{}" y="{}" font-family="sans-serif" font-size="12">{label}</text>"#,
            ox + 4.0,
            oy + 14.0
        );
        let mut path = String::new();
        for e in &graph.edges {
            if e.from.abs_diff(e.to) == 1 {
                continue;
            }
            if let (Some(a), Some(b)) = (values.get(&e.from), values.get(&e.to)) {
                let (ax, ay) = map(a.translation()[0], a.translation()[1]);
                let (bx, by) = map(b.translation()[0], b.translation()[1]);
                let _ = write!(path, "M{ax:.1} {ay:.1}L{bx:.1} {by:.1}");
            }
        }
        let _ = writeln!(
            svg,
            r##"<path d="{path}" stroke="#bbb" stroke-width="0.3" fill="none"/>"##
        );
        let mut traj = String::new();
        let mut prev: Option<usize> = None;
        for &(id, x, y) in &pts {
            let (px, py) = map(x, y);
            let cmd = if prev.is_some_and(|p| p + 1 == id) {
                'L'
            } else {
                'M'
            };
            let _ = write!(traj, "{cmd}{px:.1} {py:.1}");
            prev = Some(id);
        }
        let _ = writeln!(
            svg,
            r#"<path d="{traj}" stroke="{colour}" stroke-width="0.8" fill="none"/>"#
        );
    }
    svg.push_str("</svg>\n");
    svg
}
