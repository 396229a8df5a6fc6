//! Powell's function. `cargo run --release -p benchmarks --example powell`
use benchmarks::demos::powell;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let (x, summary) = powell::solve(&powell::tight_options(true))?;
    println!("{}", summary.full_report());
    println!("x = {x:?}");
    Ok(())
}
