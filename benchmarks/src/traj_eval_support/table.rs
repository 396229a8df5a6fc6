//! Plain-text result tables: one row per estimate (a comparison table when there are several,
//! as `evo_res` prints), and the rpg-style relative errors per sub-trajectory length.

use std::fmt::Write as _;

use vins::eval::EvaluationSummary;

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "-".to_string(), |x| format!("{x:.digits$}"))
}

/// ATE (translation and rotation), alignment scale, evo-style RPE and path length per estimate.
pub fn results_table(summaries: &[EvaluationSummary]) -> String {
    let width = summaries
        .iter()
        .map(|s| s.estimate.chars().count())
        .max()
        .unwrap_or(8)
        .max(8);
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{:<width$} {:>7} {:>6} {:>8} | {:>8} {:>8} {:>8} {:>8} {:>8} | {:>8} | {:>9} {:>9} | {:>8} {:>7}",
        "estimate", "matched", "align", "scale", "ATE rmse", "mean", "median", "std", "max",
        "rot rmse", "RPE trans", "RPE rot", "path", "ATE/len"
    );
    let _ = writeln!(
        out,
        "{:<width$} {:>7} {:>6} {:>8} | {:>8} {:>8} {:>8} {:>8} {:>8} | {:>8} | {:>9} {:>9} | {:>8} {:>7}",
        "", "", "", "", "(m)", "(m)", "(m)", "(m)", "(m)", "(deg)", "rmse (m)", "rmse (deg)", "(m)", "(%)"
    );
    for s in summaries {
        let _ = writeln!(
            out,
            "{:<width$} {:>7} {:>6} {:>8.5} | {:>8.4} {:>8.4} {:>8.4} {:>8.4} {:>8.4} | {:>8.3} | {:>9} {:>9} | {:>8.2} {:>7.3}",
            s.estimate,
            s.matched_poses,
            s.alignment,
            s.scale,
            s.ate_rmse_m,
            s.ate_mean_m,
            s.ate_median_m,
            s.ate_std_m,
            s.ate_max_m,
            s.ate_rot_rmse_deg,
            opt(s.rpe_trans_rmse_m, 4),
            opt(s.rpe_rot_rmse_deg, 3),
            s.path_length_m,
            100.0 * s.ate_rmse_per_path_length,
        );
    }
    out
}

/// Median (and RMSE) of the rpg relative errors per sub-trajectory length, per estimate.
pub fn relative_error_table(summaries: &[EvaluationSummary]) -> String {
    let width = summaries
        .iter()
        .map(|s| s.estimate.chars().count())
        .max()
        .unwrap_or(8)
        .max(8);
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{:<width$} {:>8} {:>6} | {:>9} {:>9} {:>9} | {:>9} {:>10} {:>9}",
        "estimate",
        "L (m)",
        "pairs",
        "trans med",
        "trans (%)",
        "trans rms",
        "rot med",
        "rot (°/m)",
        "yaw med"
    );
    for s in summaries {
        for r in &s.relative_errors {
            let _ = writeln!(
                out,
                "{:<width$} {:>8.2} {:>6} | {:>9} {:>9} {:>9} | {:>9} {:>10} {:>9}",
                s.estimate,
                r.distance_m,
                r.pairs,
                opt(r.translation_m.map(|x| x.median), 4),
                opt(r.translation_percent.map(|x| x.median), 3),
                opt(r.translation_m.map(|x| x.rmse), 4),
                opt(r.rotation_deg.map(|x| x.median), 3),
                opt(r.rotation_deg_per_m.map(|x| x.median), 4),
                opt(r.yaw_deg.map(|x| x.median), 3),
            );
        }
    }
    out
}
