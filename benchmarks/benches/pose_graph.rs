//! Criterion benches of pose-graph optimisation on one 2-D (intel) and one 3-D
//! (sphere2500) dataset, standard edges, from the file's values.
//!
//! The datasets come from `../shared/data/g2o/` (intel is also bundled in `data/g2o/`);
//! a bench whose file is absent is skipped with a message.
#![allow(missing_docs)] // criterion_group! generates an undocumented function

use std::path::PathBuf;

use benchmarks::pose_graph_support::{run_graph, RunConfig};
use criterion::{criterion_group, criterion_main, Criterion};
use factors::pose_graph::g2o::read_g2o;

fn find(name: &str) -> Option<PathBuf> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    [
        root.join("../data/g2o").join(name),
        root.join("../../shared/data/g2o").join(name),
    ]
    .into_iter()
    .find(|p| p.exists())
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("pose_graph");
    group.sample_size(10);
    for name in ["intel.g2o", "sphere2500.g2o"] {
        let Some(path) = find(name) else {
            eprintln!("skipping {name}: not found");
            continue;
        };
        let graph = match read_g2o(&path) {
            Ok(g) => g,
            Err(e) => {
                eprintln!("skipping {name}: {e}");
                continue;
            }
        };
        let config = RunConfig::default();
        group.bench_function(name, |b| {
            b.iter(|| run_graph(graph.clone(), name, &config).map(|o| o.report.final_cost))
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
