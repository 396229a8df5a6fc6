//! Exponential curve fitting with and without a Cauchy loss (Ceres' `curve_fitting` and
//! `robust_curve_fitting`). `cargo run --release -p benchmarks --example curve_fitting`
use benchmarks::demos::{self, curve_fitting};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let data = curve_fitting::generate_data(67, 0.3, 7);
    for robust in [false, true] {
        let fit = curve_fitting::fit(&data, robust, &demos::demo_options(true))?;
        println!("{}", fit.summary.full_report());
        println!("robust: {robust}, m = {:.4}, c = {:.4}\n", fit.m, fit.c);
    }
    Ok(())
}
