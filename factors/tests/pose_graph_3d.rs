//! 3-D pose graphs from real `EDGE_SE3:QUAT` files: the SE-Sync objective reached from the
//! chordal initialisation against the published global optima (Rosen et al., IJRR 2019, Table 2,
//! and `../shared/data/REFERENCE.md`), and the chordal initialisation's linear edges
//! gradient-checked.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use factorgraph::testing::check_cost_function_jacobians;
use factorgraph::Problem;
use factors::pose_graph::g2o::{parse_g2o, read_g2o};
use factors::pose_graph::{
    build_problem, chordal_initialisation, sesync_objective, BuildOptions, Objective, PoseGraph,
    PoseValues,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Chordal initialisation with the project's solver; `inspect` sees each linear problem first.
fn chordal_with(graph: &PoseGraph, inspect: &mut dyn FnMut(&Problem)) -> PoseValues {
    chordal_initialisation(graph, &mut |p: &mut Problem| {
        inspect(p);
        let options = solvers::Options {
            max_iterations: 5,
            initial_trust_region_radius: 1e15,
            max_trust_region_radius: 1e16,
            num_threads: 1,
            ..Default::default()
        };
        solvers::solve(p, &options)
            .map(|_| ())
            .map_err(|e| e.to_string())
    })
    .unwrap()
}

/// A random 3-D graph in g2o text: `n` vertices, a chain plus `extra` random loop edges, random
/// rotations and anisotropic information.
fn random_graph_text(rng: &mut ChaCha8Rng, n: usize, extra: usize) -> String {
    let mut quat = || {
        let q: [f64; 4] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
        let norm = q.iter().map(|c| c * c).sum::<f64>().sqrt();
        q.map(|c| c / norm)
    };
    let mut text = String::new();
    let quats: Vec<[f64; 4]> = (0..n + extra + n).map(|_| quat()).collect();
    for k in 0..n {
        let q = quats[k];
        text += &format!(
            "VERTEX_SE3:QUAT {k} {} {} {} {} {} {} {}\n",
            k as f64,
            0.5 * (k as f64).sin(),
            0.1,
            q[0],
            q[1],
            q[2],
            q[3]
        );
    }
    let mut edges: Vec<(usize, usize)> = (1..n).map(|k| (k - 1, k)).collect();
    for e in 0..extra {
        edges.push((e % n, (e * 7 + 3) % n));
    }
    for (k, (i, j)) in edges.into_iter().filter(|(i, j)| i != j).enumerate() {
        let q = quats[n + k];
        // Upper triangle of a diagonal information with distinct translation and rotation parts.
        let info = [
            40.0, 0.0, 0.0, 0.0, 0.0, 0.0, 60.0, 0.0, 0.0, 0.0, 0.0, 90.0, 0.0, 0.0, 0.0, 200.0,
            0.0, 0.0, 300.0, 0.0, 500.0,
        ];
        let info: Vec<String> = info.iter().map(|v| v.to_string()).collect();
        text += &format!(
            "EDGE_SE3:QUAT {i} {j} 1.0 0.2 -0.1 {} {} {} {} {}\n",
            q[0],
            q[1],
            q[2],
            q[3],
            info.join(" ")
        );
    }
    text
}

#[test]
fn chordal_initialization_edges_pass_the_gradient_check() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let text = random_graph_text(&mut rng, 6, 4);
    let graph = parse_g2o(&text, "random.g2o").unwrap();
    let mut checked = [0usize; 2];
    let mut inspect = |p: &Problem| {
        for r in p.residual_block_ids() {
            let view = p.residual_block(r).unwrap();
            // Check at random values, not at the (trivial) start.
            let values: Vec<Vec<f64>> = view
                .blocks
                .iter()
                .map(|&b| {
                    let size = p.parameter_block_size(b).unwrap();
                    (0..size).map(|_| rng.random_range(-1.0..1.0)).collect()
                })
                .collect();
            let params: Vec<&[f64]> = values.iter().map(|v| v.as_slice()).collect();
            let manifolds: Vec<Option<&dyn factorgraph::Manifold>> = vec![None; params.len()];
            let report = check_cost_function_jacobians(&**view.cost, &manifolds, &params, 1e-7);
            assert!(report.ok, "{report}");
            // Rotation stage: 3 × 3 matrices (9), translation stage: vectors (3).
            match params[0].len() {
                9 => checked[0] += 1,
                3 => checked[1] += 1,
                other => panic!("unexpected block size {other}"),
            }
        }
    };
    let values = chordal_with(&graph, &mut inspect);
    assert_eq!(values.len(), 6);
    assert_eq!(checked, [graph.edges.len(); 2]);
}

/// Reads `g2o/<name>`, checks its size against REFERENCE.md, solves the SE-Sync objective from
/// the chordal initialisation and compares with the published optimum `published`, printed with
/// four significant digits: agreement to half a unit of the last printed digit.
fn reaches_published_optimum(name: &str, poses: usize, edges: usize, published: f64) {
    let graph = read_g2o(factorgraph::testing::shared_data(&format!("g2o/{name}"))).unwrap();
    assert_eq!((graph.vertices.len(), graph.edges.len()), (poses, edges));
    let init = chordal_with(&graph, &mut |_| {});
    let mut built = build_problem(
        &graph,
        &init,
        &BuildOptions {
            objective: Objective::SeSync,
            ..Default::default()
        },
    )
    .unwrap();
    let summary = solvers::solve(
        &mut built.problem,
        &solvers::Options {
            max_iterations: 100,
            function_tolerance: 1e-9,
            ..Default::default()
        },
    )
    .unwrap();
    // torus3D creeps for more than 100 iterations at 1e-9 relative decrease per step, already
    // at the optimum's printed precision: usable is enough, the objective is the test.
    assert!(summary.is_solution_usable(), "{}", summary.full_report());
    let f = sesync_objective(&graph, &built.values().unwrap()).unwrap();
    let half_unit = 0.5 * 10f64.powi(published.log10().floor() as i32 - 3);
    eprintln!("{name}: F = {f:.6e} (published {published:.3e})");
    assert!(
        (f - published).abs() <= half_unit,
        "{name}: F = {f:.6e}, published {published:.3e} (± {half_unit:e})"
    );
}

#[test]
#[cfg_attr(not(shared_data), ignore = "needs ../shared/data")]
fn sphere2500_reaches_the_sesync_optimum() {
    reaches_published_optimum("sphere2500.g2o", 2500, 4949, 1.687e3);
}

#[test]
#[cfg_attr(not(shared_data), ignore = "needs ../shared/data")]
fn torus3d_reaches_the_sesync_optimum() {
    reaches_published_optimum("torus3D.g2o", 5000, 9048, 2.423e4);
}

#[test]
#[cfg_attr(not(shared_data), ignore = "needs ../shared/data")]
fn parking_garage_reaches_the_sesync_optimum() {
    reaches_published_optimum("parking-garage.g2o", 1661, 6275, 1.263);
}
