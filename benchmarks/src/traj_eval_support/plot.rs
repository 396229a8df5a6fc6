//! SVG plots of an evaluation (plotters): the top view of the aligned estimates over the
//! ground truth, the ATE over time, and a box plot of the rpg relative translation error per
//! sub-trajectory length. Several estimates share one plot.

use std::path::Path;

use plotters::prelude::*;
use vins::eval::{Evaluation, Trajectory};

use super::error::TrajEvalError;

/// One estimate in a plot: its label and its evaluation.
pub struct PlotSeries<'a> {
    /// Legend label.
    pub label: &'a str,
    /// The evaluation.
    pub evaluation: &'a Evaluation,
}

fn plot_error(path: &Path, e: impl std::fmt::Display) -> TrajEvalError {
    TrajEvalError::Plot {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

fn colour(i: usize) -> RGBColor {
    const COLOURS: [RGBColor; 8] = [
        RGBColor(31, 119, 180),
        RGBColor(214, 39, 40),
        RGBColor(44, 160, 44),
        RGBColor(255, 127, 14),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(23, 190, 207),
    ];
    COLOURS[i % COLOURS.len()]
}

fn bounds(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    });
    if lo.is_finite() && hi.is_finite() {
        (lo, hi)
    } else {
        (0.0, 1.0)
    }
}

/// Top view (x, y) of `reference` (black) and each aligned estimate, equal axis scales.
pub fn top_view_svg(
    path: &Path,
    reference: &Trajectory,
    series: &[PlotSeries<'_>],
    title: &str,
) -> Result<(), TrajEvalError> {
    let xy = |t: &Trajectory| -> Vec<(f64, f64)> {
        t.poses
            .iter()
            .map(|p| (p.translation.x, p.translation.y))
            .collect()
    };
    let all: Vec<(f64, f64)> = xy(reference)
        .into_iter()
        .chain(
            series
                .iter()
                .flat_map(|s| xy(&s.evaluation.aligned_estimate)),
        )
        .collect();
    let (x0, x1) = bounds(all.iter().map(|p| p.0));
    let (y0, y1) = bounds(all.iter().map(|p| p.1));
    let span = (x1 - x0).max(y1 - y0).max(1e-6) * 1.05;
    let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
    let root = SVGBackend::new(path, (820, 860)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| plot_error(path, e))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 20))
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(
            cx - 0.5 * span..cx + 0.5 * span,
            cy - 0.5 * span..cy + 0.5 * span,
        )
        .map_err(|e| plot_error(path, e))?;
    chart
        .configure_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .draw()
        .map_err(|e| plot_error(path, e))?;
    chart
        .draw_series(LineSeries::new(xy(reference), BLACK.stroke_width(2)))
        .map_err(|e| plot_error(path, e))?
        .label("ground truth")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(2)));
    for (i, s) in series.iter().enumerate() {
        let c = colour(i);
        chart
            .draw_series(LineSeries::new(
                xy(&s.evaluation.aligned_estimate),
                c.stroke_width(1),
            ))
            .map_err(|e| plot_error(path, e))?
            .label(format!(
                "{} ({}, ATE {:.3} m)",
                s.label, s.evaluation.alignment.method, s.evaluation.ate.translation.rmse
            ))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|e| plot_error(path, e))?;
    root.present().map_err(|e| plot_error(path, e))
}

/// ATE translation error (m) over time since the first associated pose (s).
pub fn ate_over_time_svg(
    path: &Path,
    series: &[PlotSeries<'_>],
    title: &str,
) -> Result<(), TrajEvalError> {
    let curve = |e: &Evaluation| -> Vec<(f64, f64)> {
        let stamps = &e.association.reference.timestamps;
        let t0 = stamps.first().copied().unwrap_or(0.0);
        stamps
            .iter()
            .zip(&e.ate.translation_m)
            .map(|(t, v)| (t - t0, *v))
            .collect()
    };
    let curves: Vec<Vec<(f64, f64)>> = series.iter().map(|s| curve(s.evaluation)).collect();
    let (_, t1) = bounds(curves.iter().flatten().map(|p| p.0));
    let (_, e1) = bounds(curves.iter().flatten().map(|p| p.1));
    let root = SVGBackend::new(path, (900, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| plot_error(path, e))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 20))
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..t1.max(1e-6), 0.0..(e1 * 1.05).max(1e-6))
        .map_err(|e| plot_error(path, e))?;
    chart
        .configure_mesh()
        .x_desc("time (s)")
        .y_desc("ATE translation error (m)")
        .draw()
        .map_err(|e| plot_error(path, e))?;
    for (i, (s, c)) in series.iter().zip(curves).enumerate() {
        let col = colour(i);
        chart
            .draw_series(LineSeries::new(c, col.stroke_width(1)))
            .map_err(|e| plot_error(path, e))?
            .label(s.label.to_string())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|e| plot_error(path, e))?;
    root.present().map_err(|e| plot_error(path, e))
}

/// numpy's default (linear) percentile of sorted values, `q ∈ [0, 1]`.
fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let h = q * (sorted.len() - 1) as f64;
    let (lo, hi) = (h.floor() as usize, h.ceil() as usize);
    sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
}

/// Box plot of the rpg relative translation error (m) per sub-trajectory length, one box per
/// estimate and length: box = quartiles, line = median, whiskers = the furthest values within
/// 1.5 IQR (matplotlib's rule).
pub fn rpe_boxplot_svg(
    path: &Path,
    series: &[PlotSeries<'_>],
    title: &str,
) -> Result<(), TrajEvalError> {
    let lengths: Vec<f64> = series
        .first()
        .map(|s| {
            s.evaluation
                .sub_trajectories
                .iter()
                .map(|e| e.distance_m)
                .collect()
        })
        .unwrap_or_default();
    let n_len = lengths.len().max(1);
    let mut boxes = Vec::new(); // (x centre, width, [lo, q1, med, q3, hi], colour index)
    let n_series = series.len().max(1) as f64;
    let width = 0.7 / n_series;
    for (si, s) in series.iter().enumerate() {
        for (li, e) in s.evaluation.sub_trajectories.iter().enumerate() {
            if e.translation_m.is_empty() {
                continue;
            }
            let mut v = e.translation_m.clone();
            v.sort_unstable_by(f64::total_cmp);
            let (q1, med, q3) = (quantile(&v, 0.25), quantile(&v, 0.5), quantile(&v, 0.75));
            let iqr = q3 - q1;
            let lo = v
                .iter()
                .copied()
                .find(|&x| x >= q1 - 1.5 * iqr)
                .unwrap_or(q1);
            let hi = v
                .iter()
                .rev()
                .copied()
                .find(|&x| x <= q3 + 1.5 * iqr)
                .unwrap_or(q3);
            let x = li as f64 - 0.35 + width * (si as f64 + 0.5);
            boxes.push((x, width * 0.8, [lo, q1, med, q3, hi], si));
        }
    }
    let (_, top) = bounds(boxes.iter().map(|b| b.2[4]));
    let root = SVGBackend::new(path, (900, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| plot_error(path, e))?;
    let labels = lengths.clone();
    let formatter = move |x: &f64| -> String {
        let i = x.round();
        if (x - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < labels.len() {
            format!("{:.2}", labels[i as usize])
        } else {
            String::new()
        }
    };
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 20))
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(-0.5..n_len as f64 - 0.5, 0.0..(top * 1.08).max(1e-6))
        .map_err(|e| plot_error(path, e))?;
    chart
        .configure_mesh()
        .x_labels(n_len + 1)
        .x_label_formatter(&formatter)
        .disable_x_mesh()
        .x_desc("sub-trajectory length (m)")
        .y_desc("relative translation error (m)")
        .draw()
        .map_err(|e| plot_error(path, e))?;
    for &(x, w, [lo, q1, med, q3, hi], si) in &boxes {
        let c = colour(si);
        let (l, r) = (x - 0.5 * w, x + 0.5 * w);
        chart
            .draw_series([
                Rectangle::new([(l, q1), (r, q3)], c.mix(0.25).filled()),
                Rectangle::new([(l, q1), (r, q3)], c.stroke_width(1)),
            ])
            .map_err(|e| plot_error(path, e))?;
        chart
            .draw_series([
                PathElement::new(vec![(l, med), (r, med)], c.stroke_width(2)),
                PathElement::new(vec![(x, q3), (x, hi)], c.stroke_width(1)),
                PathElement::new(vec![(x, q1), (x, lo)], c.stroke_width(1)),
                PathElement::new(
                    vec![(x - 0.25 * w, hi), (x + 0.25 * w, hi)],
                    c.stroke_width(1),
                ),
                PathElement::new(
                    vec![(x - 0.25 * w, lo), (x + 0.25 * w, lo)],
                    c.stroke_width(1),
                ),
            ])
            .map_err(|e| plot_error(path, e))?;
    }
    for (si, s) in series.iter().enumerate() {
        let c = colour(si);
        chart
            .draw_series(std::iter::empty::<Rectangle<(f64, f64)>>())
            .map_err(|e| plot_error(path, e))?
            .label(s.label.to_string())
            .legend(move |(x, y)| {
                Rectangle::new([(x, y - 5), (x + 15, y + 5)], c.mix(0.5).filled())
            });
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|e| plot_error(path, e))?;
    root.present().map_err(|e| plot_error(path, e))
}

#[cfg(test)]
mod tests {
    use super::quantile;

    #[test]
    fn quantiles_match_numpy() {
        let v = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(quantile(&v, 0.25), 1.75);
        assert_eq!(quantile(&v, 0.5), 2.5);
        assert_eq!(quantile(&[5.0], 0.75), 5.0);
    }
}
