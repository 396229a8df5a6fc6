//! BAL benches: Jacobian evaluation (analytic and autodiff residuals) with the program evaluator
//! on a real problem, and one full solve of a small real problem.
//!
//! The evaluation bench uses `$BAL_BENCH_FILE`, else `../shared/data/bal/problem-21-11315-pre.txt`
//! when present, else the bundled `data/bal/gtsam-dubrovnik-3-7-pre.txt`.
// `criterion_group!` generates an undocumented public function.
#![allow(missing_docs)]

use std::hint::black_box;
use std::path::{Path, PathBuf};

use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use factorgraph::program::{Evaluator, Program, ProgramOptions};
use factors::bal::{read_bal, BalCost, BalProblem};

fn evaluation_file() -> PathBuf {
    if let Ok(path) = std::env::var("BAL_BENCH_FILE") {
        return PathBuf::from(path);
    }
    if factorgraph::testing::shared_data_available() {
        factorgraph::testing::shared_data("bal/problem-21-11315-pre.txt")
    } else {
        bundled()
    }
}

fn bundled() -> PathBuf {
    factorgraph::testing::bundled_data("bal/gtsam-dubrovnik-3-7-pre.txt")
}

fn load(path: &Path) -> BalProblem {
    match read_bal(path) {
        Ok(bal) => bal,
        Err(e) => panic!("{e}"),
    }
}

fn bench_evaluation(c: &mut Criterion) {
    let path = evaluation_file();
    let bal = load(&path);
    let name = path
        .file_name()
        .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
    let mut group = c.benchmark_group(format!("bal_evaluate/{name}"));
    for (label, kind) in [
        ("analytic", BalCost::Analytic),
        ("autodiff", BalCost::AutoDiff),
    ] {
        let (problem, _, _) = bal
            .build_problem_with(None, kind)
            .unwrap_or_else(|e| panic!("{e}"));
        let program =
            Program::new(&problem, &ProgramOptions::default()).unwrap_or_else(|e| panic!("{e}"));
        let mut evaluator = Evaluator::new(&program);
        let mut residuals = vec![0.0; program.num_residuals()];
        let mut jacobian = program.jacobian_structure().create_matrix();
        let state = problem.state().to_vec();
        group.bench_function(format!("jacobian/{label}"), |b| {
            b.iter(|| {
                let cost = evaluator.evaluate(
                    &program,
                    black_box(&state),
                    true,
                    &mut residuals,
                    Some(&mut jacobian),
                );
                black_box(cost.is_ok())
            })
        });
        group.bench_function(format!("residuals/{label}"), |b| {
            b.iter(|| {
                let cost =
                    evaluator.evaluate(&program, black_box(&state), true, &mut residuals, None);
                black_box(cost.is_ok())
            })
        });
    }
    group.bench_function("read_bal", |b| {
        b.iter(|| black_box(load(&path).num_observations()))
    });
    group.finish();
}

fn bench_solve(c: &mut Criterion) {
    let bal = load(&bundled());
    let options = solvers::Options {
        num_threads: 1,
        ..Default::default()
    };
    c.bench_function("bal_solve/gtsam-dubrovnik-3-7", |b| {
        b.iter_batched(
            || bal.build_problem(None).unwrap_or_else(|e| panic!("{e}")).0,
            |mut problem| {
                let summary = solvers::solve(&mut problem, &options);
                black_box(summary.map(|s| s.final_cost).ok())
            },
            BatchSize::SmallInput,
        )
    });
}

/// Schur elimination and reduced-system factorisation, separately, on the evaluation problem
/// (Jacobi-scaled Jacobian at the start, LM diagonal of radius 1e4), 1 and 2 threads.
fn bench_schur(c: &mut Criterion) {
    let path = evaluation_file();
    let bal = load(&path);
    let name = path
        .file_name()
        .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
    let (problem, _, _) = bal.build_problem(None).unwrap_or_else(|e| panic!("{e}"));
    let options = solvers::Options::default();
    let (program, num_e) =
        solvers::internals::schur_program(&problem, &options).unwrap_or_else(|e| panic!("{e}"));
    let mut evaluator = Evaluator::new(&program);
    let mut residuals = vec![0.0; program.num_residuals()];
    let mut jacobian = program.jacobian_structure().create_matrix();
    let state = problem.state().to_vec();
    evaluator
        .evaluate(&program, &state, true, &mut residuals, Some(&mut jacobian))
        .unwrap_or_else(|e| panic!("{e:?}"));
    let mut norms = vec![0.0; jacobian.num_cols()];
    jacobian.squared_column_norms(&mut norms);
    let scale: Vec<f64> = norms.iter().map(|n| 1.0 / (1.0 + n.sqrt())).collect();
    jacobian.scale_columns(&scale);
    jacobian.squared_column_norms(&mut norms);
    let d: Vec<f64> = norms.iter().map(|n| (n.max(1e-6) / 1e4).sqrt()).collect();
    let b: Vec<f64> = residuals.iter().map(|r| -r).collect();
    let mut group = c.benchmark_group(format!("bal_schur/{name}"));
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap_or_else(|e| panic!("{e}"));
        let mut phases = solvers::internals::SchurPhases::new(num_e, threads);
        pool.install(|| phases.eliminate(&jacobian, &b, &d))
            .unwrap_or_else(|e| panic!("{e}"));
        group.bench_function(format!("eliminate/{threads}_threads"), |bench| {
            bench.iter(|| pool.install(|| phases.eliminate(black_box(&jacobian), &b, &d)))
        });
        group.bench_function(
            format!("eliminate_and_factorize/{threads}_threads"),
            |bench| {
                bench.iter(|| {
                    pool.install(|| {
                        phases.eliminate(black_box(&jacobian), &b, &d)?;
                        phases.factorize()
                    })
                })
            },
        );
    }
    group.finish();
}

criterion_group!(benches, bench_evaluation, bench_schur, bench_solve);
criterion_main!(benches);
