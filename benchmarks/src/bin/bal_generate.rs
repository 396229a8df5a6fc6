//! Writes a synthetic BAL problem (see `benchmarks::bal_support::synthetic`).
//!
//! ```text
//! cargo run --release -p benchmarks --bin bal_generate -- --cameras 50 --points 5000 \
//!     --seed 1 --noise-px 0.5 --out /tmp/synthetic-50.txt [--ground-truth GT.txt]
//! ```

use std::path::PathBuf;

use benchmarks::bal_support::synthetic::{generate, SyntheticOptions};
use clap::Parser;
use factors::bal::write_bal;

/// Generate a synthetic BAL problem: cameras along a circle looking outward at a band of
/// points, frustum/distance visibility, pixel noise, perturbed start.
#[derive(Debug, Parser)]
#[command(version)]
struct Args {
    /// Number of cameras.
    #[arg(long, default_value_t = 20)]
    cameras: usize,
    /// Number of points to create (points seen by fewer than two cameras are dropped).
    #[arg(long, default_value_t = 2000)]
    points: usize,
    /// RNG seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Pixel noise standard deviation.
    #[arg(long, default_value_t = 0.5)]
    noise_px: f64,
    /// Rotation perturbation of the start (radians, per angle-axis component).
    #[arg(long, default_value_t = 2e-3)]
    rotation_noise: f64,
    /// Camera-centre perturbation of the start (metres, per component).
    #[arg(long, default_value_t = 0.02)]
    translation_noise: f64,
    /// Point perturbation of the start (metres, per component).
    #[arg(long, default_value_t = 0.05)]
    point_noise: f64,
    /// Output BAL file (`.bz2` to compress).
    #[arg(long)]
    out: PathBuf,
    /// Also write the ground truth (same observations, true values) here.
    #[arg(long)]
    ground_truth: Option<PathBuf>,
}

fn main() -> std::process::ExitCode {
    match run(Args::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(args: Args) -> Result<(), Box<dyn std::error::Error>> {
    let options = SyntheticOptions {
        num_cameras: args.cameras,
        num_points: args.points,
        seed: args.seed,
        noise_px: args.noise_px,
        rotation_noise: args.rotation_noise,
        translation_noise: args.translation_noise,
        point_noise: args.point_noise,
        ..Default::default()
    };
    let synthetic = generate(&options)?;
    write_bal(&args.out, &synthetic.problem)?;
    if let Some(path) = &args.ground_truth {
        write_bal(path, &synthetic.ground_truth)?;
    }
    let p = &synthetic.problem;
    println!(
        "{}: {} cameras, {} points, {} observations; start RMS {:.3} px, ground-truth RMS {:.3} px",
        args.out.display(),
        p.num_cameras,
        p.num_points,
        p.num_observations(),
        p.reprojection_rms().unwrap_or(f64::NAN),
        synthetic
            .ground_truth
            .reprojection_rms()
            .unwrap_or(f64::NAN)
    );
    Ok(())
}
