//! The example of README.md, kept compiling: `cargo run --release -p benchmarks --example readme`.
use factorgraph::loss::CauchyLoss;
use factorgraph::{AutoDiffCostFunction, CostFunctor, Problem, Scalar};

/// r = y − exp(m x + c): one observation of an exponential curve; blocks m (1) and c (1).
struct Exponential {
    x: f64,
    y: f64,
}

impl CostFunctor for Exponential {
    const NUM_RESIDUALS: usize = 1;
    const PARAMETER_SIZES: &'static [usize] = &[1, 1];
    fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
        r[0] = -(p[0][0] * self.x + p[1][0]).exp() + self.y;
        true
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let data = [(0.0, 1.1), (1.0, 1.5), (2.0, 2.0), (3.0, 2.7), (4.0, 3.7)];
    let mut problem = Problem::new();
    let m = problem.add_parameter_block(&[0.0]);
    let c = problem.add_parameter_block(&[0.0]);
    for (x, y) in data {
        // Jet size 2 = total number of parameters the residual reads (checked at compile time).
        let cost = AutoDiffCostFunction::<_, 2>::new(Exponential { x, y });
        problem.add_residual_block(cost, Some(Box::new(CauchyLoss::new(0.5))), &[m, c])?;
    }
    let summary = solvers::solve(&mut problem, &solvers::Options::default())?;
    println!("{}", summary.full_report());
    println!(
        "m = {}, c = {}",
        problem.parameter_values(m)?[0],
        problem.parameter_values(c)?[0]
    );
    Ok(())
}
