//! 2-D robot localisation from odometry and range/bearing to known landmarks.
//! `cargo run --release -p benchmarks --example localization_2d`
use benchmarks::demos::{self, localization_2d};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let result = localization_2d::solve(60, 3, &demos::demo_options(true))?;
    println!("{}", result.summary.full_report());
    println!(
        "position RMS: {:.3} m -> {:.3} m",
        result.initial_rms, result.final_rms
    );
    Ok(())
}
