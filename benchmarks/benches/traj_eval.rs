//! Criterion bench of `vins::eval`: a synthetic 30,000-pose ground truth (200 Hz) against a
//! 3,000-pose estimate (20 Hz): association, SE(3) alignment, ATE, RPE (1 frame), rpg relative
//! errors at five lengths and the JSON summary.
#![allow(missing_docs)] // criterion_group! generates an undocumented function

use benchmarks::traj_eval_support::synthetic_pair;
use criterion::{criterion_group, criterion_main, Criterion};
use vins::eval::{evaluate, EvaluationOptions};

fn bench(c: &mut Criterion) {
    let (reference, estimate) = synthetic_pair(30_000, 3_000, 7);
    let options = EvaluationOptions::default();
    match evaluate(&reference, &estimate, &options) {
        Ok(r) => eprintln!(
            "synthetic pair: {} matched of {} estimate poses, ATE {:.4} m, {} RPE pairs, {} sub-trajectory lengths",
            r.association.matched(),
            estimate.len(),
            r.ate.translation.rmse,
            r.rpe.as_ref().map_or(0, |e| e.pairs.len()),
            r.sub_trajectories.len()
        ),
        Err(e) => {
            eprintln!("skipping: the synthetic evaluation failed: {e}");
            return;
        }
    }
    let mut group = c.benchmark_group("traj_eval");
    group.sample_size(20);
    group.bench_function("evaluate_30000_vs_3000_with_json", |b| {
        b.iter(|| {
            let result = evaluate(&reference, &estimate, &options);
            let json = result
                .map(|r| serde_json::to_string(&r.summary("estimate")).unwrap_or_default())
                .unwrap_or_default();
            std::hint::black_box(json)
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
