//! BAL benches: Jacobian evaluation (analytic and autodiff residuals) with the program evaluator
//! on a real problem, and one full solve of a small real problem.
//!
//! The evaluation bench uses `$BAL_BENCH_FILE`, else `/work/shared/data/bal/problem-21-11315-pre.txt`
//! when present, else the bundled `data/bal/gtsam-dubrovnik-3-7-pre.txt`.
// `criterion_group!` generates an undocumented public function.
#![allow(missing_docs)]

use std::hint::black_box;
use std::path::{Path, PathBuf};

use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use factorgraph::program::{Evaluator, Program, ProgramOptions};
use factors::bal::{read_bal, BalCost, BalProblem};

const SHARED_PROBLEM: &str = "/work/shared/data/bal/problem-21-11315-pre.txt";

fn bundled() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/bal/gtsam-dubrovnik-3-7-pre.txt")
}

fn evaluation_file() -> PathBuf {
    if let Ok(path) = std::env::var("BAL_BENCH_FILE") {
        return PathBuf::from(path);
    }
    let shared = PathBuf::from(SHARED_PROBLEM);
    if shared.exists() {
        shared
    } else {
        bundled()
    }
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

criterion_group!(benches, bench_evaluation, bench_solve);
criterion_main!(benches);
