//! Runs the bundled demos and prints their solver reports.
//!
//! `cargo run --release -p benchmarks --bin demo`

use benchmarks::demos::{self, curve_fitting, localization_2d, powell, registration_3d};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    println!("=== Curve fitting y = exp(m x + c), 30 % outliers, plain least squares");
    let data = curve_fitting::generate_data(67, 0.3, 7);
    let plain = curve_fitting::fit(&data, false, &demos::demo_options(true))?;
    println!("{}", plain.summary.full_report());
    println!(
        "m = {:.4}, c = {:.4} (true {}, {})\n",
        plain.m,
        plain.c,
        curve_fitting::TRUE_M,
        curve_fitting::TRUE_C
    );

    println!("=== Same data with a Cauchy loss (scale 0.5)");
    let robust = curve_fitting::fit(&data, true, &demos::demo_options(true))?;
    println!("{}", robust.summary.full_report());
    println!(
        "m = {:.4}, c = {:.4} (true {}, {})\n",
        robust.m,
        robust.c,
        curve_fitting::TRUE_M,
        curve_fitting::TRUE_C
    );

    println!("=== Powell's function");
    let (x, summary) = powell::solve(&powell::tight_options(true))?;
    println!("{}", summary.full_report());
    println!("x = {x:?}\n");

    println!("=== 2-D localisation: 60 poses, odometry + range/bearing to 5 landmarks");
    let loc = localization_2d::solve(60, 3, &demos::demo_options(true))?;
    println!("{}", loc.summary.full_report());
    println!(
        "position RMS error: dead reckoning {:.3} m -> optimised {:.3} m\n",
        loc.initial_rms, loc.final_rms
    );

    println!("=== 3-D point-set registration: 500 points, rotation on the quaternion manifold");
    let reg = registration_3d::solve(500, 11, &demos::demo_options(true))?;
    println!("{}", reg.summary.full_report());
    println!(
        "rotation error {:.2e} rad, translation error {:.2e}",
        reg.rotation_error, reg.translation_error
    );
    Ok(())
}
