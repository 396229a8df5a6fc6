//! `calibrate`: calibrate a camera from chessboard corners and report intrinsics, distortion,
//! per-view poses, RMS reprojection error and standard deviations.
//!
//! ```text
//! cargo run --release -p benchmarks --bin calibrate -- [CORNERS.txt]
//!     [--model pinhole-radtan|kannala-brandt|mei] [--json OUT.json] [--plot residuals.svg]
//!     [--linear-solver dense-schur|dense-cholesky|dense-qr|sparse-cholesky] [--repeat N]
//!     [--max-iterations N] [--function-tolerance F] [--parameter-tolerance P]
//!     [--gradient-tolerance G]
//! ```
//!
//! `benchmarks/peers/calibration_timing.py` times it against OpenCV's
//! `calibrateCameraExtended` (alternating runs, paired ratios).
//!
//! The corner file has an `image_size W H` line, a `board COLS ROWS SQUARE` line (corner `k`
//! at `(k mod COLS, k div COLS, 0)·SQUARE`) and `VIEW CORNER_ID U V` rows; `#` starts a
//! comment. The default is the bundled `data/calib/opencv_left_corners.txt` (OpenCV's
//! `left01…left14` samples).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use benchmarks::cli::LinearSolverArg;
use clap::Parser;
use plotters::prelude::*;
use serde_json::json;
use vins::calibration::{
    calibrate_kind, CalibrationModelKind, CalibrationOptions, CalibrationResult, CornerFile,
};

#[derive(Parser, Debug)]
#[command(
    name = "calibrate",
    about = "Calibrate a camera from planar chessboard corners."
)]
struct Args {
    /// Corner file (default: the bundled OpenCV sample corners).
    corners: Option<PathBuf>,
    /// `pinhole-radtan` (OpenCV's k1 k2 p1 p2 k3), `kannala-brandt` or `mei`.
    #[arg(long, default_value = "pinhole-radtan")]
    model: String,
    /// Maximum Levenberg–Marquardt iterations.
    #[arg(long, default_value_t = 100)]
    max_iterations: usize,
    /// Relative cost decrease that ends the solve (default: `CalibrationOptions`'s).
    #[arg(long)]
    function_tolerance: Option<f64>,
    /// Relative step size that ends the solve (OpenCV's rule: 2.2e-16, with 30 iterations).
    #[arg(long)]
    parameter_tolerance: Option<f64>,
    /// Max-norm of the gradient that ends the solve.
    #[arg(long)]
    gradient_tolerance: Option<f64>,
    /// Linear solver of the joint refinement.
    #[arg(long, value_enum, default_value = "dense-schur")]
    linear_solver: LinearSolverArg,
    /// Run the calibration N times and report the median solve time.
    #[arg(long, default_value_t = 1)]
    repeat: usize,
    /// Write the JSON report here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Write an SVG of the per-view residuals here.
    #[arg(long)]
    plot: Option<PathBuf>,
    /// Do not print the per-view table.
    #[arg(long)]
    quiet: bool,
}

fn default_corners() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/calib/opencv_left_corners.txt")
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        f64::NAN
    } else if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

fn report(res: &CalibrationResult, file: &Path, solve_time_s: f64, repeat: usize, quiet: bool) {
    println!("calibrate: {} ({} model)", file.display(), res.model);
    println!(
        "views {}  corners {}  iterations {}  ({})",
        res.views.len(),
        res.num_observations,
        res.iterations,
        res.termination
    );
    println!(
        "rms_px {:.12}  (closed-form start {:.6})  sigma^2 {:.6e} px^2",
        res.rms_px, res.initial_rms_px, res.residual_variance
    );
    if let Some(note) = &res.covariance_note {
        println!("standard deviations unavailable: {note}");
    }
    for (i, name) in res.intrinsic_names.iter().enumerate() {
        let std = res.std_devs.get(i).copied().unwrap_or(f64::NAN);
        println!("{name:>8} {:>22.14}  std {std:.6e}", res.intrinsics[i]);
    }
    println!(
        "solve_time_s {solve_time_s:.6} (median of {repeat})  total_time_s {:.6}",
        res.total_time_s
    );
    if !quiet {
        println!(
            "view  corners  rms_px     rotation_vector (rad)            translation (board units)"
        );
        for v in &res.views {
            let w = factorgraph::lie::log_so3(&v.camera_from_board.rotation);
            let t = v.camera_from_board.translation;
            println!(
                "{:>4}  {:>7}  {:.6}  [{:+.6}, {:+.6}, {:+.6}]  [{:+.6}, {:+.6}, {:+.6}]",
                v.view,
                v.residuals.len(),
                v.rms_px,
                w.x,
                w.y,
                w.z,
                t.x,
                t.y,
                t.z
            );
        }
    }
}

fn json_report(res: &CalibrationResult, solve_time_s: f64) -> serde_json::Value {
    let std_devs: serde_json::Map<String, serde_json::Value> = res
        .intrinsic_names
        .iter()
        .zip(&res.std_devs)
        .map(|(n, s)| {
            (
                n.to_string(),
                if s.is_finite() { json!(s) } else { json!(null) },
            )
        })
        .collect();
    let views: Vec<serde_json::Value> = res
        .views
        .iter()
        .map(|v| {
            let w = factorgraph::lie::log_so3(&v.camera_from_board.rotation);
            let t = v.camera_from_board.translation;
            json!({
                "view": v.view,
                "corners": v.residuals.len(),
                "rms_px": v.rms_px,
                "rotation_vector": [w.x, w.y, w.z],
                "translation": [t.x, t.y, t.z],
            })
        })
        .collect();
    let k = &res.intrinsics;
    json!({
        "model": res.model,
        "rms_px": res.rms_px,
        "fx": k[0],
        "fy": k[1],
        "cx": k[2],
        "cy": k[3],
        "intrinsic_names": res.intrinsic_names,
        "intrinsics": res.intrinsics,
        "distortion": k[4..].to_vec(),
        "std_devs": std_devs,
        "covariance_note": res.covariance_note,
        "residual_variance_px2": res.residual_variance,
        "initial_rms_px": res.initial_rms_px,
        "num_observations": res.num_observations,
        "iterations": res.iterations,
        "termination": res.termination,
        "solve_time_s": solve_time_s,
        "total_time_s": res.total_time_s,
        "views": views,
    })
}

/// Two panels: per-view RMS (bars) and every residual vector (scatter, coloured by view).
fn residual_svg(res: &CalibrationResult, path: &Path) -> Result<(), Box<dyn std::error::Error>> {
    let root = SVGBackend::new(path, (1100, 500)).into_drawing_area();
    root.fill(&WHITE)?;
    let (left, right) = root.split_horizontally(550);
    let n = res.views.len();
    let max_rms = res
        .views
        .iter()
        .map(|v| v.rms_px)
        .fold(0.0, f64::max)
        .max(1e-9);
    let mut bars = ChartBuilder::on(&left)
        .caption(
            format!("per-view RMS ({}; total {:.4} px)", res.model, res.rms_px),
            ("sans-serif", 18),
        )
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(-0.5..(n as f64 - 0.5), 0.0..max_rms * 1.15)?;
    bars.configure_mesh()
        .x_desc("view (index in file order)")
        .y_desc("RMS reprojection error (px)")
        .draw()?;
    bars.draw_series(res.views.iter().enumerate().map(|(i, v)| {
        Rectangle::new(
            [(i as f64 - 0.35, 0.0), (i as f64 + 0.35, v.rms_px)],
            Palette99::pick(i).filled(),
        )
    }))?;
    let lim = res
        .views
        .iter()
        .flat_map(|v| v.residuals.iter())
        .map(|(_, r)| r.x.abs().max(r.y.abs()))
        .filter(|x| x.is_finite())
        .fold(0.0, f64::max)
        .max(1e-9)
        * 1.1;
    let mut scatter = ChartBuilder::on(&right)
        .caption("residuals u, v (px), colour = view", ("sans-serif", 18))
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(-lim..lim, -lim..lim)?;
    scatter
        .configure_mesh()
        .x_desc("du (px)")
        .y_desc("dv (px)")
        .draw()?;
    for (i, v) in res.views.iter().enumerate() {
        scatter.draw_series(
            v.residuals
                .iter()
                .map(|(_, r)| Circle::new((r.x, r.y), 2, Palette99::pick(i).filled())),
        )?;
    }
    root.present()?;
    Ok(())
}

fn run(args: Args) -> Result<(), Box<dyn std::error::Error>> {
    let kind: CalibrationModelKind = args.model.parse()?;
    let file = args.corners.clone().unwrap_or_else(default_corners);
    let corners = CornerFile::read(&file)?;
    let defaults = CalibrationOptions::default();
    let options = CalibrationOptions {
        max_iterations: args.max_iterations,
        linear_solver: args.linear_solver.into(),
        function_tolerance: args
            .function_tolerance
            .unwrap_or(defaults.function_tolerance),
        parameter_tolerance: args
            .parameter_tolerance
            .unwrap_or(defaults.parameter_tolerance),
        gradient_tolerance: args
            .gradient_tolerance
            .unwrap_or(defaults.gradient_tolerance),
        ..defaults
    };
    let repeat = args.repeat.max(1);
    let mut times = Vec::with_capacity(repeat);
    let mut result = None;
    for _ in 0..repeat {
        let res = calibrate_kind(kind, &corners, &options)?;
        times.push(res.solve_time_s);
        result = Some(res);
    }
    let res = result.ok_or("no calibration run")?;
    let solve_time_s = median(&mut times);
    report(&res, &file, solve_time_s, repeat, args.quiet);
    if let Some(path) = &args.json {
        std::fs::write(
            path,
            serde_json::to_string_pretty(&json_report(&res, solve_time_s))?,
        )?;
    }
    if let Some(path) = &args.plot {
        residual_svg(&res, path)?;
    }
    Ok(())
}

fn main() -> ExitCode {
    match run(Args::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
