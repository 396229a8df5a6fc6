//! 3-D point-set registration with the rotation on the quaternion manifold.
//! `cargo run --release -p benchmarks --example registration_3d`
use benchmarks::demos::{self, registration_3d};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let result = registration_3d::solve(500, 11, &demos::demo_options(true))?;
    println!("{}", result.summary.full_report());
    println!(
        "rotation error {:.2e} rad, translation error {:.2e}",
        result.rotation_error, result.translation_error
    );
    Ok(())
}
