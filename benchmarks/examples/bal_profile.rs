//! Solves a BAL file with the given linear solver and thread count and prints the timing
//! breakdown; a quick profiling harness (the full runner is the `bal` binary).
//! `cargo run --release -p benchmarks --example bal_profile -- FILE [solver] [threads]`
use benchmarks::cli::LinearSolverArg;
use clap::ValueEnum;
use factors::bal::read_bal;
use solvers::Options;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let path = args
        .get(1)
        .ok_or("usage: bal_profile FILE [solver] [threads]")?;
    let solver = args.get(2).map_or("sparse-schur", |s| s.as_str());
    let threads: usize = args.get(3).map_or(Ok(1), |s| s.parse())?;
    let bal = read_bal(path)?;
    let (mut problem, _, _) = bal.build_problem(None)?;
    let options = Options {
        linear_solver: LinearSolverArg::from_str(solver, false)?.into(),
        num_threads: threads,
        ..Default::default()
    };
    let summary = solvers::solve(&mut problem, &options)?;
    let t = &summary.times;
    println!(
        "{solver} threads {threads}: iterations {} final {:.6e} total {:.4} s | pre {:.4} res {:.4} jac {:.4} lin {:.4} | {}",
        summary.num_iterations(),
        summary.final_cost,
        t.total_s,
        t.preprocessor_s,
        t.residual_evaluation_s,
        t.jacobian_evaluation_s,
        t.linear_solver_s,
        summary.termination.name()
    );
    Ok(())
}
