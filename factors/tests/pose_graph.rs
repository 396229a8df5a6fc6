//! Pose-graph factors, g2o I/O, initialisation and end-to-end solves.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use factorgraph::lie::{Se2, Se3};
use factorgraph::loss::LossSpec;
use factorgraph::manifold::{Euclidean, Se2Manifold, Se2Retraction, Se3Manifold, Se3Retraction};
use factorgraph::testing::check_cost_function_jacobians;
use factorgraph::value::BlockValue;
use factorgraph::{CostFunction, Manifold, Problem};
use factors::pose_graph::g2o::{parse_g2o, to_g2o_string, G2oError};
use factors::pose_graph::{
    build_problem, chordal_initialization, g2o_chi2, odometry_initialization, sesync_objective,
    values_from_file, BuildOptions, Edge, EuclideanPrior, FourDofEdge, IsotropicPose2Edge,
    IsotropicPose3Edge, IsotropicWeights, Objective, Pose, PoseGraph, PosePrior2, PosePrior3,
    PoseValues, RelativePose2Edge, RelativePose3Edge, Vertex,
};
use nalgebra::{UnitQuaternion, Vector3, Vector6};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

fn random_pose3(rng: &mut ChaCha8Rng) -> [f64; 7] {
    let q: [f64; 4] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
    let n = q.iter().map(|c| c * c).sum::<f64>().sqrt().max(1e-3);
    [
        rng.random_range(-3.0..3.0),
        rng.random_range(-3.0..3.0),
        rng.random_range(-3.0..3.0),
        q[0] / n,
        q[1] / n,
        q[2] / n,
        q[3] / n,
    ]
}

fn random_info(rng: &mut ChaCha8Rng, n: usize) -> Vec<f64> {
    let a: Vec<f64> = (0..n * n).map(|_| rng.random_range(-1.0..1.0)).collect();
    let mut m = vec![0.0; n * n];
    for r in 0..n {
        for c in 0..n {
            m[r * n + c] = (0..n).map(|k| a[r * n + k] * a[c * n + k]).sum::<f64>()
                + if r == c { 0.5 } else { 0.0 };
        }
    }
    m
}

fn se3_pose(t: &Se3) -> [f64; 7] {
    t.to_storage()
}

fn pose3_to_se3(x: &[f64]) -> Se3 {
    Se3::read(x).unwrap()
}

#[track_caller]
fn check(cost: &dyn CostFunction, manifolds: &[Option<&dyn Manifold>], params: &[&[f64]]) {
    let report = check_cost_function_jacobians(cost, manifolds, params, 1e-6);
    assert!(report.ok, "{report}");
}

#[test]
fn pose_graph_se3_edge_jacobians_both_retractions() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for retraction in [Se3Retraction::Decoupled, Se3Retraction::Group] {
        let m = Se3Manifold::new(retraction);
        for _ in 0..20 {
            let a = random_pose3(&mut rng);
            let b = random_pose3(&mut rng);
            let meas = random_pose3(&mut rng);
            let info = random_info(&mut rng, 6);
            let meas = pose3_to_se3(&meas);
            let edge = RelativePose3Edge::with_retraction(&meas, &info, retraction).unwrap();
            check(&edge, &[Some(&m), Some(&m)], &[&a, &b]);
            let prior = PosePrior3::new(&meas, &info, retraction).unwrap();
            check(&prior, &[Some(&m)], &[&a]);
            let w = IsotropicWeights {
                kappa: 2.5,
                tau: 0.7,
            };
            let iso = IsotropicPose3Edge::new(&meas, w, retraction).unwrap();
            check(&iso, &[Some(&m), Some(&m)], &[&a, &b]);
        }
    }
}

#[test]
fn pose_graph_se2_edge_jacobians_both_retractions() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    for retraction in [Se2Retraction::Decoupled, Se2Retraction::Group] {
        let m = Se2Manifold::new(retraction);
        for _ in 0..20 {
            let mut p = || {
                [
                    rng.random_range(-3.0..3.0),
                    rng.random_range(-3.0..3.0),
                    rng.random_range(-3.0..3.0),
                ]
            };
            let (a, b, meas) = (p(), p(), p());
            // Stay away from the ±π cut of the angle residual for the numeric reference.
            let mut b = b;
            b[2] = factorgraph::lie::wrap_angle(a[2] + meas[2] + 0.3);
            let info = random_info(&mut rng, 3);
            let edge = RelativePose2Edge::with_retraction(&meas, &info, retraction).unwrap();
            check(&edge, &[Some(&m), Some(&m)], &[&a, &b]);
            let prior = PosePrior2::new(
                &[meas[0], meas[1], factorgraph::lie::wrap_angle(a[2] - 0.4)],
                &info,
                retraction,
            )
            .unwrap();
            check(&prior, &[Some(&m)], &[&a]);
            let iso = IsotropicPose2Edge::new(
                &meas,
                IsotropicWeights {
                    kappa: 3.0,
                    tau: 0.4,
                },
                retraction,
            )
            .unwrap();
            check(&iso, &[Some(&m), Some(&m)], &[&a, &b]);
        }
    }
}

#[test]
fn pose_graph_euclidean_prior_and_four_dof_jacobians() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let e4 = Euclidean::new(4);
    for _ in 0..10 {
        let a: [f64; 4] = std::array::from_fn(|_| rng.random_range(-2.0..2.0));
        let mut b: [f64; 4] = std::array::from_fn(|_| rng.random_range(-2.0..2.0));
        b[3] = a[3] + 0.5;
        let prior = EuclideanPrior::new(&a, &random_info(&mut rng, 4)).unwrap();
        check(&prior, &[Some(&e4)], &[&b]);
        let edge =
            FourDofEdge::odometry([0.3, -0.2, 0.1], 0.2, 0.1, -0.05, [1.0, 2.0, 0.5, 3.0]).unwrap();
        check(&edge, &[Some(&e4), Some(&e4)], &[&a, &b]);
    }
}

#[test]
fn pose_graph_edge_zero_at_exact_measurement() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let a = random_pose3(&mut rng);
    let b = random_pose3(&mut rng);
    let meas = se3_pose(&pose3_to_se3(&a).inverse().compose(&pose3_to_se3(&b)));
    let info = random_info(&mut rng, 6);
    let edge = RelativePose3Edge::new(&pose3_to_se3(&meas), &info).unwrap();
    let e = edge.error(&a, &b).unwrap();
    assert!(e.iter().all(|v| v.abs() < 1e-12), "{e:?}");
    // g2o convention: the error is expressed in the measurement frame. A pure translation
    // offset δ in frame a appears rotated by R̃ᵀ.
    let ta = pose3_to_se3(&a);
    let delta = Vector3::new(0.1, 0.0, 0.0);
    let tb_shifted = Se3::new(
        pose3_to_se3(&b).rotation,
        pose3_to_se3(&b).translation + ta.rotation * delta,
    );
    let e = edge.error(&a, &se3_pose(&tb_shifted)).unwrap();
    let expected = pose3_to_se3(&meas).rotation.inverse() * delta;
    for k in 0..3 {
        assert!((e[k] - expected[k]).abs() < 1e-12);
    }
}

fn noisy_loop_graph_3d(rng: &mut ChaCha8Rng, sigma_t: f64, sigma_r: f64) -> (PoseGraph, Vec<Se3>) {
    // Ground truth: two loops of a helix-like circle.
    let n = 60;
    let truth: Vec<Se3> = (0..n)
        .map(|k| {
            let a = 2.0 * std::f64::consts::PI * k as f64 / 30.0;
            Se3::new(
                UnitQuaternion::from_euler_angles(0.0, 0.0, a + 1.5),
                Vector3::new(5.0 * a.cos(), 5.0 * a.sin(), 0.05 * k as f64),
            )
        })
        .collect();
    let nt = Normal::new(0.0, sigma_t).unwrap();
    let nr = Normal::new(0.0, sigma_r).unwrap();
    let mut info = vec![0.0; 36];
    for k in 0..6 {
        info[k * 7] = if k < 3 {
            1.0 / (sigma_t * sigma_t)
        } else {
            1.0 / (4.0 * sigma_r * sigma_r)
        };
    }
    let mut edges = Vec::new();
    let mut add = |i: usize, j: usize, rng: &mut ChaCha8Rng| {
        let rel = truth[i].inverse().compose(&truth[j]);
        let xi = Vector6::from_fn(|r, _| {
            if r < 3 {
                nt.sample(rng)
            } else {
                nr.sample(rng)
            }
        });
        let noisy = rel.compose(&Se3::exp(&xi));
        edges.push(Edge {
            from: i,
            to: j,
            measurement: Pose::Se3(noisy),
            information: info.clone(),
        });
    };
    for i in 0..n - 1 {
        add(i, i + 1, rng);
    }
    for i in 0..n - 30 {
        if i % 3 == 0 {
            add(i, i + 30, rng);
        }
    }
    (
        PoseGraph {
            vertices: Vec::new(),
            edges,
            fixed: Vec::new(),
        },
        truth,
    )
}

fn solve_graph(graph: &PoseGraph, values: &PoseValues, options: &BuildOptions) -> PoseValues {
    let mut built = build_problem(graph, values, options).unwrap();
    let summary = solvers::solve(
        &mut built.problem,
        &solvers::Options {
            max_iterations: 100,
            num_threads: 1,
            ..Default::default()
        },
    )
    .unwrap();
    assert!(summary.is_solution_usable(), "{}", summary.full_report());
    built.values().unwrap()
}

fn chordal(graph: &PoseGraph) -> PoseValues {
    chordal_initialization(graph, &mut |p: &mut Problem| {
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

fn max_error_3d(values: &PoseValues, truth: &[Se3]) -> (f64, f64) {
    let t0 = truth[0];
    let v0 = pose3_to_se3(&values[&0].to_storage());
    let align = t0.compose(&v0.inverse());
    let mut et: f64 = 0.0;
    let mut er: f64 = 0.0;
    for (k, t) in truth.iter().enumerate() {
        let est = align.compose(&pose3_to_se3(&values[&k].to_storage()));
        et = et.max((est.translation - t.translation).norm());
        er = er.max(est.rotation.angle_to(&t.rotation));
    }
    (et, er)
}

#[test]
fn pose_graph_synthetic_3d_converges_and_huber_rejects_wrong_loop() {
    let mut rng = ChaCha8Rng::seed_from_u64(10);
    let (graph, truth) = noisy_loop_graph_3d(&mut rng, 0.02, 0.005);
    let odo = odometry_initialization(&graph).unwrap();
    let (et0, _) = max_error_3d(&odo, &truth);
    let solved = solve_graph(&graph, &odo, &BuildOptions::default());
    let (et, er) = max_error_3d(&solved, &truth);
    assert!(
        et < 0.3 && er < 0.06 && et < 0.5 * et0,
        "translation {et} rotation {er} (odometry {et0})"
    );
    // Within the noise: χ² at the optimum is about the number of degrees of freedom
    // (6·69 residuals − 6·59 parameters = 60), far below the odometry start.
    let chi2 = g2o_chi2(&graph, &solved).unwrap();
    assert!(chi2 < 60.0 + 5.0 * 120f64.sqrt(), "chi2 {chi2}");
    // Same from the chordal initialisation, and with the isotropic objective.
    let init = chordal(&graph);
    let iso = solve_graph(
        &graph,
        &init,
        &BuildOptions {
            objective: Objective::SeSync,
            ..Default::default()
        },
    );
    let (et, er) = max_error_3d(&iso, &truth);
    assert!(
        et < 0.3 && er < 0.06,
        "isotropic: translation {et} rotation {er}"
    );

    // A wrong loop closure between far-apart poses.
    let mut bad = graph.clone();
    let info = bad.edges[0].information.clone();
    bad.edges.push(Edge {
        from: 5,
        to: 50,
        measurement: Pose::Se3(Se3::identity()),
        information: info,
    });
    let huber = BuildOptions {
        loss: Some(LossSpec::Huber(factorgraph::loss::HuberLoss::new(1.0))),
        ..Default::default()
    };
    let robust = solve_graph(&bad, &solved, &huber);
    let (et, er) = max_error_3d(&robust, &truth);
    assert!(
        et < 0.35 && er < 0.07,
        "with a wrong loop and Huber: {et} {er}"
    );
    // The robust solution stays close to the correct one.
    let reference: Vec<Se3> = solved
        .values()
        .map(|p| pose3_to_se3(&p.to_storage()))
        .collect();
    let (d, _) = max_error_3d(&robust, &reference);
    let plain = solve_graph(&bad, &solved, &BuildOptions::default());
    let (d_plain, _) = max_error_3d(&plain, &reference);
    assert!(
        d < 0.25 && d < 0.2 * d_plain,
        "moved {d} (without Huber {d_plain})"
    );
}

#[test]
fn pose_graph_synthetic_2d_converges_and_huber_rejects_wrong_loop() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let n = 80;
    let truth: Vec<Se2> = (0..n)
        .map(|k| {
            let a = 2.0 * std::f64::consts::PI * k as f64 / 40.0;
            Se2::new(
                4.0 * a.cos(),
                4.0 * a.sin(),
                a + std::f64::consts::FRAC_PI_2,
            )
        })
        .collect();
    let (st, sr) = (0.02, 0.005);
    let info = vec![
        1.0 / (st * st),
        0.0,
        0.0,
        0.0,
        1.0 / (st * st),
        0.0,
        0.0,
        0.0,
        1.0 / (sr * sr),
    ];
    let nt = Normal::new(0.0, st).unwrap();
    let nr = Normal::new(0.0, sr).unwrap();
    let mut edges = Vec::new();
    let mut add = |i: usize, j: usize, rng: &mut ChaCha8Rng| {
        let rel = truth[i].inverse().compose(&truth[j]);
        let noisy = Se2::new(
            rel.translation.x + nt.sample(rng),
            rel.translation.y + nt.sample(rng),
            rel.angle + nr.sample(rng),
        );
        edges.push(Edge {
            from: i,
            to: j,
            measurement: Pose::Se2(noisy),
            information: info.clone(),
        });
    };
    for i in 0..n - 1 {
        add(i, i + 1, &mut rng);
    }
    for i in (0..n - 40).step_by(4) {
        add(i, i + 40, &mut rng);
    }
    let graph = PoseGraph {
        vertices: Vec::new(),
        edges,
        fixed: Vec::new(),
    };
    let err = |values: &PoseValues| -> f64 {
        let align = truth[0].compose(
            &Se2::new(
                values[&0].to_storage()[0],
                values[&0].to_storage()[1],
                values[&0].to_storage()[2],
            )
            .inverse(),
        );
        truth
            .iter()
            .enumerate()
            .map(|(k, t)| {
                let v = values[&k].to_storage();
                let est = align.compose(&Se2::new(v[0], v[1], v[2]));
                (est.translation - t.translation).norm()
            })
            .fold(0.0, f64::max)
    };
    let solved = solve_graph(
        &graph,
        &odometry_initialization(&graph).unwrap(),
        &BuildOptions::default(),
    );
    assert!(err(&solved) < 0.15, "{}", err(&solved));
    let chordal_init = chordal(&graph);
    assert!(
        err(&chordal_init) < 0.5,
        "chordal init {}",
        err(&chordal_init)
    );
    let mut bad = graph.clone();
    bad.edges.push(Edge {
        from: 3,
        to: 60,
        measurement: Pose::Se2(Se2::new(0.5, 0.0, 0.0)),
        information: info.clone(),
    });
    let plain = solve_graph(&bad, &solved, &BuildOptions::default());
    let robust = solve_graph(
        &bad,
        &solved,
        &BuildOptions {
            loss: Some(LossSpec::Huber(factorgraph::loss::HuberLoss::new(1.0))),
            ..Default::default()
        },
    );
    assert!(
        err(&robust) < 0.2,
        "robust {} plain {}",
        err(&robust),
        err(&plain)
    );
    assert!(err(&robust) < err(&plain));
}

#[test]
fn pose_graph_four_dof_recovers_yaw_drift() {
    // Truth: poses with roll/pitch, positions on a loop. Odometry edges from the truth, a loop
    // closure from the last pose back to the first; the initial guess has a growing yaw drift.
    let n = 40;
    let truth: Vec<([f64; 3], f64, f64, f64)> = (0..n)
        .map(|k| {
            let a = 2.0 * std::f64::consts::PI * k as f64 / n as f64;
            (
                [3.0 * a.cos(), 3.0 * a.sin(), 0.1 * a.sin()],
                0.05 * a.cos(),
                0.03 * a.sin(),
                factorgraph::lie::wrap_angle(a + 1.57),
            )
        })
        .collect();
    let rel = |i: usize, j: usize| {
        let (pi, roll, pitch, yaw) = truth[i];
        let r = factorgraph::lie::rotation_from_rpy(roll, pitch, yaw);
        let d = Vector3::from(truth[j].0) - Vector3::from(pi);
        let p = r.transpose() * d;
        (
            [p.x, p.y, p.z],
            factorgraph::lie::wrap_angle(truth[j].3 - yaw),
            roll,
            pitch,
        )
    };
    let mut problem = Problem::new();
    let blocks: Vec<_> = (0..n)
        .map(|k| {
            let (p, _, _, yaw) = truth[k];
            // Drift: yaw error growing along the trajectory, positions rotated accordingly.
            let drift = 0.01 * k as f64;
            let (s, c) = drift.sin_cos();
            problem.add_parameter_block(&[
                c * p[0] - s * p[1],
                s * p[0] + c * p[1],
                p[2],
                yaw + drift,
            ])
        })
        .collect();
    for i in 0..n - 1 {
        let (p, yaw, roll, pitch) = rel(i, i + 1);
        let e = FourDofEdge::odometry(p, yaw, roll, pitch, [1.0; 4]).unwrap();
        problem
            .add_residual_block(e, None, &[blocks[i], blocks[i + 1]])
            .unwrap();
    }
    for (i, j) in [(n - 1, 0), (n - 2, 1)] {
        let (p, yaw, roll, pitch) = rel(i, j);
        let e = FourDofEdge::loop_closure(p, yaw, roll, pitch, [1.0, 1.0, 1.0, 1.0]).unwrap();
        let loss = e.loss(1.0);
        problem
            .add_residual_block(e, loss, &[blocks[i], blocks[j]])
            .unwrap();
    }
    problem.set_constant(blocks[0]).unwrap();
    solvers::solve(
        &mut problem,
        &solvers::Options {
            max_iterations: 100,
            num_threads: 1,
            ..Default::default()
        },
    )
    .unwrap();
    for k in 0..n {
        let v = problem.parameter_values(blocks[k]).unwrap();
        let (p, _, _, yaw) = truth[k];
        let dp = ((v[0] - p[0]).powi(2) + (v[1] - p[1]).powi(2) + (v[2] - p[2]).powi(2)).sqrt();
        assert!(dp < 1e-5, "pose {k}: position error {dp}");
        assert!(
            factorgraph::lie::wrap_angle(v[3] - yaw).abs() < 1e-6,
            "pose {k}: yaw"
        );
    }
}

const SMALL_2D: &str =
    "# comment\nVERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1.5 0.25 0.1\nVERTEX_SE2 2 2.5 1 0.3\n\
EDGE_SE2 0 1 1.5 0.2 0.1 100 0 0 100 0 1000\nEDGE_SE2 1 2 1 0.7 0.2 100 1 0 100 0 1000\n\
EDGE_SE2 0 2 2.4 1.1 0.31 50 0 0 50 0 500\nFIX 0\n";

#[test]
fn pose_graph_g2o_round_trip_and_errors() {
    let g = parse_g2o(SMALL_2D, "small.g2o").unwrap();
    assert_eq!(
        (g.vertices.len(), g.edges.len(), g.fixed.as_slice()),
        (3, 3, &[0][..])
    );
    assert_eq!(g.edges[1].information[1], 1.0);
    assert_eq!(g.edges[1].information[3], 1.0);
    let again = parse_g2o(&to_g2o_string(&g), "again.g2o").unwrap();
    assert_eq!(g, again);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let g3 = PoseGraph {
        vertices: (0..3)
            .map(|id| Vertex {
                id,
                pose: Pose::Se3(pose3_to_se3(&random_pose3(&mut rng))),
            })
            .collect(),
        edges: vec![Edge {
            from: 0,
            to: 2,
            measurement: Pose::Se3(pose3_to_se3(&random_pose3(&mut rng))),
            information: random_info(&mut rng, 6),
        }],
        fixed: vec![],
    };
    // Information written as its upper triangle: symmetric matrices round-trip exactly.
    let back = parse_g2o(&to_g2o_string(&g3), "g3").unwrap();
    assert_eq!(g3.vertices, back.vertices);
    for (a, b) in g3.edges[0]
        .information
        .iter()
        .zip(&back.edges[0].information)
    {
        assert!((a - b).abs() <= 1e-15 * a.abs().max(1.0));
    }
    for (text, line) in [
        ("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 0 0\n", 2),
        ("VERTEX_SE2 0 0 0 0\n\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 x\n", 3),
        ("FOO 1 2\n", 1),
        ("VERTEX_SE3:QUAT 0 0 0 0 0 0 0 0\n", 1),
        ("VERTEX_SE2 -1 0 0 0\n", 1),
        ("VERTEX_SE2 0 nan 0 0\n", 1),
    ] {
        match parse_g2o(text, "bad.g2o") {
            Err(G2oError::Parse {
                file,
                line: l,
                message,
            }) => {
                assert_eq!(file, "bad.g2o");
                assert_eq!(l, line, "{message}");
                let shown = G2oError::Parse {
                    file,
                    line: l,
                    message,
                }
                .to_string();
                assert!(shown.starts_with(&format!("bad.g2o:{line}: ")), "{shown}");
            }
            other => panic!("{text:?}: {other:?}"),
        }
    }
    assert!(factors::pose_graph::g2o::read_g2o("/nonexistent/x.g2o").is_err());
}

#[test]
fn pose_graph_small_2d_solves_and_objectives() {
    let g = parse_g2o(SMALL_2D, "small.g2o").unwrap();
    let values = values_from_file(&g).unwrap();
    let solved = solve_graph(&g, &values, &BuildOptions::default());
    assert_eq!(solved[&0], values[&0]);
    assert!(g2o_chi2(&g, &solved).unwrap() < g2o_chi2(&g, &values).unwrap());
    let f = sesync_objective(&g, &solved).unwrap();
    assert!(f.is_finite() && f > 0.0);
}

#[test]
fn pose_graph_intel_reaches_sesync_optimum() {
    let path = factorgraph::testing::bundled_data("g2o/intel.g2o");
    let graph = factors::pose_graph::g2o::read_g2o(&path).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    assert_eq!(parse_g2o(&to_g2o_string(&graph), "x").unwrap(), graph);
    assert_eq!(
        graph.edges.len(),
        text.lines().filter(|l| l.starts_with("EDGE")).count()
    );
    let init = chordal(&graph);
    let solved = solve_graph(
        &graph,
        &init,
        &BuildOptions {
            objective: Objective::SeSync,
            ..Default::default()
        },
    );
    let f = sesync_objective(&graph, &solved).unwrap();
    assert!((f - 52.3482).abs() / 52.3482 < 1e-3, "F = {f}");
}

#[test]
fn se3_edges_and_priors_take_typed_poses_and_reject_non_finite_ones() {
    let info: Vec<f64> = (0..36)
        .map(|k| if k % 7 == 0 { 1.0 } else { 0.0 })
        .collect();
    let bad = Se3::new(
        nalgebra::UnitQuaternion::identity(),
        nalgebra::Vector3::new(f64::NAN, 0.0, 0.0),
    );
    assert!(matches!(
        RelativePose3Edge::new(&bad, &info),
        Err(factors::pose_graph::PoseGraphError::InvalidMeasurement)
    ));
    assert!(matches!(
        PosePrior3::new(&bad, &info, Se3Retraction::Decoupled),
        Err(factors::pose_graph::PoseGraphError::InvalidMeasurement)
    ));
    let w = IsotropicWeights {
        kappa: 1.0,
        tau: 1.0,
    };
    assert!(matches!(
        IsotropicPose3Edge::new(&bad, w, Se3Retraction::Decoupled),
        Err(factors::pose_graph::PoseGraphError::InvalidMeasurement)
    ));
    assert!(RelativePose3Edge::new(&Se3::identity(), &info).is_ok());
}
