//! Criterion benches of pose-graph optimisation on one 2-D (intel) and one 3-D
//! (sphere2500) dataset, standard edges, from the file's values.
//!
//! intel is bundled in `data/g2o/`; sphere2500 comes from `../shared/data/g2o/` and is skipped
//! with a message when the shared data is absent.
#![allow(missing_docs)] // criterion_group! generates an undocumented function

use std::path::PathBuf;

use benchmarks::pose_graph_support::{run_graph, RunConfig};
use criterion::{criterion_group, criterion_main, Criterion};
use factors::pose_graph::g2o::read_g2o;

/// The bundled copy when there is one, else the shared copy (`None` without shared data).
fn find(name: &str) -> Option<PathBuf> {
    let bundled = factorgraph::testing::workspace_root()
        .join("data/g2o")
        .join(name);
    if bundled.exists() {
        Some(bundled)
    } else if factorgraph::testing::shared_data_available() {
        Some(factorgraph::testing::shared_data(&format!("g2o/{name}")))
    } else {
        None
    }
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("pose_graph");
    group.sample_size(10);
    for name in ["intel.g2o", "sphere2500.g2o"] {
        let Some(path) = find(name) else {
            eprintln!("skipping {name}: needs ../shared/data");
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
