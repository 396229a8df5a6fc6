//! `traj-eval`: evaluate trajectory estimates against a ground truth (ATE, RPE, rpg relative
//! errors), with the numbers of evo and rpg_trajectory_evaluation.
//!
//! ```text
//! cargo run --release -p benchmarks --bin traj-eval -- GROUND_TRUTH ESTIMATE [ESTIMATE…]
//!     [--align none|first|se3|sim3|posyaw] [--n-to-align N] [--t-max-diff S] [--t-offset S]
//!     [--interpolate] [--delta D --delta-unit f|m|deg --all-pairs] [--distances 10,20]
//!     [--json FILE] [--plot DIR] [--errors-csv DIR]
//! ```

use std::collections::HashMap;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use benchmarks::traj_eval_support::{
    ate_over_time_svg, relative_error_table, results_table, rpe_boxplot_svg, top_view_svg,
    PlotSeries, TrajEvalError,
};
use clap::Parser;
use vins::eval::{
    evaluate, read_trajectory, write_pose_errors_csv, AlignmentMethod, DeltaUnit, Evaluation,
    EvaluationOptions, TrajectoryFormat,
};

#[derive(Parser, Debug)]
#[command(
    name = "traj-eval",
    about = "Evaluate trajectory estimates against a ground truth: absolute trajectory error (ATE), \
             evo-style relative pose error (RPE) and rpg-style relative error over sub-trajectories, \
             after timestamp association and alignment (none, first pose, SE(3), Sim(3), 4-DoF \
             position+yaw). Reads TUM, EuRoC csv, KITTI, rpg and OpenVINS files (detected). \
             Prints a comparison table; writes JSON, per-pose error csv and SVG plots."
)]
struct Args {
    /// The ground-truth trajectory.
    ground_truth: PathBuf,
    /// One or more estimated trajectories.
    #[arg(required = true)]
    estimates: Vec<PathBuf>,
    /// Alignment: none, first, se3, sim3 or posyaw.
    #[arg(long, default_value = "se3")]
    align: String,
    /// Align on the first N associated poses only (evo --n_to_align).
    #[arg(long)]
    n_to_align: Option<usize>,
    /// Largest stamp difference of an associated pair (s).
    #[arg(long, default_value_t = 0.01)]
    t_max_diff: f64,
    /// Added to the estimates' stamps before association (s).
    #[arg(long, default_value_t = 0.0)]
    t_offset: f64,
    /// Interpolate the denser trajectory at the other's stamps (linear position, slerp rotation).
    #[arg(long)]
    interpolate: bool,
    /// Force the ground truth's format (tum, euroc-gt, euroc-pose, kitti, rpg-id, openvins).
    #[arg(long)]
    gt_format: Option<String>,
    /// Force the estimates' format.
    #[arg(long)]
    est_format: Option<String>,
    /// RPE step.
    #[arg(long, default_value_t = 1.0)]
    delta: f64,
    /// RPE step unit: f (frames), m (metres) or deg.
    #[arg(long, default_value = "f")]
    delta_unit: String,
    /// RPE over all pairs instead of consecutive ones.
    #[arg(long)]
    all_pairs: bool,
    /// rpg sub-trajectory lengths (m), comma-separated; default 10,20,30,40,50 % of the
    /// ground truth's path length (truncated to cm, as rpg_trajectory_evaluation).
    #[arg(long, value_delimiter = ',')]
    distances: Vec<f64>,
    /// Labels of the estimates, comma-separated (default: their file or folder names).
    #[arg(long, value_delimiter = ',')]
    names: Vec<String>,
    /// Write the JSON report (an array, one object per estimate) here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Write SVG plots (top view, ATE over time, RPE box plot) into this folder.
    #[arg(long)]
    plot: Option<PathBuf>,
    /// Write one per-pose error csv per estimate into this folder.
    #[arg(long)]
    errors_csv: Option<PathBuf>,
}

fn options(args: &Args) -> Result<EvaluationOptions, TrajEvalError> {
    let mut o = EvaluationOptions::default();
    o.association.max_time_difference = args.t_max_diff;
    o.association.time_offset = args.t_offset;
    o.association.interpolate = args.interpolate;
    o.alignment.method = args.align.parse::<AlignmentMethod>()?;
    o.alignment.num_poses = args.n_to_align;
    o.rpe.delta = args.delta;
    o.rpe.unit = args.delta_unit.parse::<DeltaUnit>()?;
    o.rpe.all_pairs = args.all_pairs;
    o.sub_trajectories.distances = args.distances.clone();
    o.validate()?;
    Ok(o)
}

/// File names, or `folder/file` when several estimates share a file name (rpg layouts).
fn labels(paths: &[PathBuf], names: &[String]) -> Result<Vec<String>, TrajEvalError> {
    if !names.is_empty() {
        if names.len() != paths.len() {
            return Err(TrajEvalError::Usage(format!(
                "--names has {} labels for {} estimates",
                names.len(),
                paths.len()
            )));
        }
        return Ok(names.to_vec());
    }
    let file = |p: &Path| {
        p.file_name().map_or_else(
            || p.display().to_string(),
            |f| f.to_string_lossy().into_owned(),
        )
    };
    let mut count: HashMap<String, usize> = HashMap::new();
    for p in paths {
        *count.entry(file(p)).or_default() += 1;
    }
    Ok(paths
        .iter()
        .map(|p| {
            let f = file(p);
            match p.parent().and_then(|d| d.file_name()) {
                Some(dir)
                    if count.get(&f).copied().unwrap_or(0) > 1
                        || paths.len() == 1 && f.starts_with("stamped_") =>
                {
                    format!("{}/{f}", dir.to_string_lossy())
                }
                _ => f,
            }
        })
        .collect())
}

fn format_arg(s: &Option<String>) -> Result<Option<TrajectoryFormat>, TrajEvalError> {
    Ok(match s {
        Some(s) => Some(s.parse::<TrajectoryFormat>()?),
        None => None,
    })
}

fn create_dir(dir: &Path) -> Result<(), TrajEvalError> {
    std::fs::create_dir_all(dir).map_err(|source| TrajEvalError::Io {
        path: dir.to_path_buf(),
        source,
    })
}

fn safe_file_name(label: &str) -> String {
    label
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// Writes to stdout, ignoring a closed pipe (`traj-eval … | head`).
fn emit(text: &str) {
    let _ = std::io::stdout().lock().write_all(text.as_bytes());
}

fn run(args: &Args) -> Result<(), TrajEvalError> {
    let mut options = options(args)?;
    let reference = read_trajectory(&args.ground_truth, format_arg(&args.gt_format)?)?;
    if options.sub_trajectories.distances.is_empty() {
        // As rpg: the lengths are fractions of the whole ground truth's path, the same for
        // every estimate (so that a comparison box plot shares its lengths).
        options.sub_trajectories.distances =
            options.sub_trajectories.lengths(reference.path_length());
    }
    let est_format = format_arg(&args.est_format)?;
    let labels = labels(&args.estimates, &args.names)?;
    let mut evaluations: Vec<Evaluation> = Vec::with_capacity(args.estimates.len());
    for path in &args.estimates {
        let estimate = read_trajectory(path, est_format)?;
        evaluations.push(evaluate(&reference, &estimate, &options)?);
    }
    let summaries: Vec<_> = evaluations
        .iter()
        .zip(&labels)
        .map(|(e, l)| e.summary(l))
        .collect();
    emit(&format!(
        "ground truth {} ({} poses, {:.2} m); association max Δt {} s, offset {} s{}; RPE δ = {} {}{}\n\n",
        args.ground_truth.display(),
        reference.len(),
        reference.path_length(),
        options.association.max_time_difference,
        options.association.time_offset,
        if options.association.interpolate { ", interpolated" } else { "" },
        options.rpe.delta,
        options.rpe.unit,
        if options.rpe.all_pairs { ", all pairs" } else { "" },
    ));
    emit(&results_table(&summaries));
    emit("\nrelative error over sub-trajectories (rpg):\n");
    emit(&relative_error_table(&summaries));
    if let Some(path) = &args.json {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            create_dir(dir)?;
        }
        let text = serde_json::to_string_pretty(&summaries)?;
        std::fs::write(path, text + "\n").map_err(|source| TrajEvalError::Io {
            path: path.clone(),
            source,
        })?;
        emit(&format!("\nwrote {}\n", path.display()));
    }
    if let Some(dir) = &args.errors_csv {
        create_dir(dir)?;
        for (e, l) in evaluations.iter().zip(&labels) {
            let path = dir.join(format!("{}_pose_errors.csv", safe_file_name(l)));
            write_pose_errors_csv(&path, e)?;
            emit(&format!("wrote {}\n", path.display()));
        }
    }
    if let Some(dir) = &args.plot {
        create_dir(dir)?;
        let series: Vec<PlotSeries<'_>> = evaluations
            .iter()
            .zip(&labels)
            .map(|(evaluation, label)| PlotSeries { label, evaluation })
            .collect();
        let name = args
            .ground_truth
            .file_name()
            .map_or_else(String::new, |f| f.to_string_lossy().into_owned());
        let top = dir.join("top_view.svg");
        top_view_svg(
            &top,
            &reference,
            &series,
            &format!("top view, aligned ({}) vs {name}", options.alignment.method),
        )?;
        let ate = dir.join("ate_over_time.svg");
        ate_over_time_svg(&ate, &series, "ATE translation error over time")?;
        let rpe = dir.join("rpe_boxplot.svg");
        rpe_boxplot_svg(
            &rpe,
            &series,
            "relative translation error per sub-trajectory length",
        )?;
        for p in [top, ate, rpe] {
            emit(&format!("wrote {}\n", p.display()));
        }
    }
    Ok(())
}

fn main() -> ExitCode {
    match run(&Args::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
