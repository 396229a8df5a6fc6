//! Robust losses, bounds and orderings in combination: covariance with a robust loss against
//! its closed form; bounds on a manifold block and on eliminated blocks with every strategy and
//! every linear solver (Schur included), checked by the KKT conditions; AMD and nested
//! dissection selected explicitly.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use factorgraph::loss::{CauchyLoss, TolerantLoss};
use factorgraph::manifold::Se3Manifold;
use factorgraph::{
    AutoDiffCostFunction, CostFunctor, EvaluateOptions, LossFunction, ParameterBlockId, Problem,
    Scalar,
};
use solvers::{
    Covariance, CovarianceAlgorithm, CovarianceOptions, DoglegKind, FillReducingOrdering,
    LinearSolverKind, Options, Termination, TrustRegionStrategy,
};

/// r = (x − y) / σ.
struct Measurement {
    y: f64,
    sigma: f64,
}
impl CostFunctor for Measurement {
    const NUM_RESIDUALS: usize = 1;
    const PARAMETER_SIZES: &'static [usize] = &[1];
    fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
        r[0] = (p[0][0] - self.y) / self.sigma;
        true
    }
}

/// A kernel's name, constructor and corrected Gauss-Newton weight `w(s)`.
type LossCase<'a> = (
    &'static str,
    fn() -> Box<dyn LossFunction>,
    &'a dyn Fn(f64) -> f64,
);

#[test]
fn covariance_with_a_robust_loss_matches_the_closed_form() {
    // C = 1 / Σᵢ wᵢ Jᵢ², Jᵢ = 1/σ, with the corrected Gauss-Newton weight wᵢ = ρ′(sᵢ) when
    // ρ″ ≤ 0 (Cauchy) and wᵢ = ρ′ + 2 sᵢ ρ″ when ρ″ > 0 (tolerant), sᵢ = rᵢ²; ρ written out here.
    let ys = [0.0, 0.1, -0.1, 3.0];
    let sigma = 0.5;
    let x0 = 0.05;
    let c: f64 = 1.0;
    let cauchy_weight = |s: f64| 1.0 / (1.0 + s / (c * c));
    let (a, b) = (1.0, 2.0);
    let tolerant_weight = |s: f64| {
        let sig = 1.0 / (1.0 + (-(s - a) / b).exp());
        sig + 2.0 * s * sig * (1.0 - sig) / b
    };
    let cases: [LossCase<'_>; 2] = [
        ("cauchy", || Box::new(CauchyLoss::new(1.0)), &cauchy_weight),
        (
            "tolerant",
            || Box::new(TolerantLoss::new(1.0, 2.0)),
            &tolerant_weight,
        ),
    ];
    for (name, loss, weight) in cases {
        let mut problem = Problem::new();
        let x = problem.add_parameter_block(&[x0]);
        for &y in &ys {
            problem
                .add_residual_block(
                    AutoDiffCostFunction::<_, 1>::new(Measurement { y, sigma }),
                    Some(loss()),
                    &[x],
                )
                .unwrap();
        }
        let information: f64 = ys
            .iter()
            .map(|y| {
                let s = ((x0 - y) / sigma).powi(2);
                weight(s) / (sigma * sigma)
            })
            .sum();
        for algorithm in [
            CovarianceAlgorithm::SparseCholesky,
            CovarianceAlgorithm::DenseSvd,
        ] {
            let options = CovarianceOptions {
                algorithm,
                ..Default::default()
            };
            let cov = Covariance::compute(&problem, &[(x, x)], &options).unwrap();
            let v = cov.block(x, x).unwrap()[(0, 0)];
            assert!(
                (v - 1.0 / information).abs() < 1e-12 * v,
                "{name} {algorithm:?}: {v} vs {}",
                1.0 / information
            );
            // Without the loss: σ² / n.
            let plain = Covariance::compute(
                &problem,
                &[(x, x)],
                &CovarianceOptions {
                    apply_loss: false,
                    ..options
                },
            )
            .unwrap();
            let v = plain.block(x, x).unwrap()[(0, 0)];
            assert!((v - sigma * sigma / ys.len() as f64).abs() < 1e-15, "{v}");
        }
    }
}

/// Rotates `v` by the unit quaternion `q = [x, y, z, w]` (the `Se3Manifold` storage order):
/// `v' = v + w t + q_v × t`, `t = 2 q_v × v`.
fn rotate<T: Scalar>(q: &[T], v: [T; 3]) -> [T; 3] {
    let cross = |a: [T; 3], b: [T; 3]| {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    };
    let qv = [q[0], q[1], q[2]];
    let c = cross(qv, v);
    let t = [c[0] * 2.0, c[1] * 2.0, c[2] * 2.0];
    let u = cross(qv, t);
    [
        v[0] + q[3] * t[0] + u[0],
        v[1] + q[3] * t[1] + u[1],
        v[2] + q[3] * t[2] + u[2],
    ]
}

/// A landmark `p` (3) observed at `z` in the body frame of pose `T_wb` (7, `[t, q_xyzw]`):
/// `r = p − (R_wb z + t)`, the residual in the world frame.
struct Observation {
    z: [f64; 3],
}
impl CostFunctor for Observation {
    const NUM_RESIDUALS: usize = 3;
    const PARAMETER_SIZES: &'static [usize] = &[7, 3];
    fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
        let (pose, point) = (p[0], p[1]);
        let z = [
            T::from_f64(self.z[0]),
            T::from_f64(self.z[1]),
            T::from_f64(self.z[2]),
        ];
        let w = rotate(&pose[3..7], z);
        for k in 0..3 {
            r[k] = point[k] - (w[k] + pose[k]);
        }
        true
    }
}

/// A direct measurement of a landmark: `r = (p − m) / σ`.
struct PointPrior {
    m: [f64; 3],
    sigma: f64,
}
impl CostFunctor for PointPrior {
    const NUM_RESIDUALS: usize = 3;
    const PARAMETER_SIZES: &'static [usize] = &[3];
    fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
        for k in 0..3 {
            r[k] = (p[0][k] - self.m[k]) / self.sigma;
        }
        true
    }
}

struct Bounded {
    problem: Problem,
    pose: ParameterBlockId,
    points: Vec<ParameterBlockId>,
}

/// One pose on `Se3Manifold` and eight landmarks; the data put the pose at `t_z ≈ −1` and
/// landmark 0 at `x ≈ 2`, and the bounds `t_z ≥ 0` and `p₀ₓ ≤ 1.5` are active at the optimum.
fn bounded() -> Bounded {
    let mut problem = Problem::new();
    // True pose: a rotation of 0.3 rad about (1, 2, 2)/3, t = (0.5, −0.2, −1).
    let (s, c) = (0.15f64.sin(), 0.15f64.cos());
    let q = [s / 3.0, 2.0 * s / 3.0, 2.0 * s / 3.0, c];
    let t = [0.5, -0.2, -1.0];
    let pose = problem
        .add_parameter_block_on(
            &[0.0, 0.0, 0.5, 0.0, 0.0, 0.0, 1.0],
            Se3Manifold::decoupled(),
        )
        .unwrap();
    let mut points = Vec::new();
    for k in 0..8 {
        let f = k as f64;
        let z = [(0.7 * f).sin() * 2.0, (1.3 * f).cos(), 0.5 * f - 1.0];
        let w = rotate(&q, z);
        let truth = [w[0] + t[0], w[1] + t[1], w[2] + t[2]];
        let truth = if k == 0 {
            [2.0, truth[1], truth[2]]
        } else {
            truth
        };
        // A feasible start (p₀ₓ below its bound).
        let start_x = if k == 0 { 1.0 } else { truth[0] + 0.3 };
        let p = problem.add_parameter_block(&[start_x, truth[1] - 0.2, truth[2] + 0.1]);
        // Slightly inconsistent data (non-zero cost at the optimum).
        let noise = [0.01 * (f + 1.0).sin(), -0.02 * f.cos(), 0.015];
        problem
            .add_residual_block(
                AutoDiffCostFunction::<_, 10>::new(Observation {
                    z: [z[0] + noise[0], z[1] + noise[1], z[2] + noise[2]],
                }),
                None,
                &[pose, p],
            )
            .unwrap();
        problem
            .add_residual_block(
                AutoDiffCostFunction::<_, 3>::new(PointPrior {
                    m: [
                        truth[0] - noise[1],
                        truth[1] + noise[2],
                        truth[2] - noise[0],
                    ],
                    sigma: 0.5,
                }),
                None,
                &[p],
            )
            .unwrap();
        points.push(p);
    }
    problem.set_lower_bound(pose, 2, 0.0).unwrap();
    problem.set_upper_bound(points[0], 0, 1.5).unwrap();
    Bounded {
        problem,
        pose,
        points,
    }
}

/// The strategies compared.
const STRATEGIES: [(TrustRegionStrategy, DoglegKind); 3] = [
    (
        TrustRegionStrategy::LevenbergMarquardt,
        DoglegKind::Traditional,
    ),
    (TrustRegionStrategy::Dogleg, DoglegKind::Traditional),
    (TrustRegionStrategy::Dogleg, DoglegKind::Subspace),
];

fn solve_bounded(
    linear_solver: LinearSolverKind,
    strategy: TrustRegionStrategy,
    dogleg_kind: DoglegKind,
) -> (Bounded, solvers::Summary) {
    let mut b = bounded();
    let options = Options {
        linear_solver,
        trust_region_strategy: strategy,
        dogleg_kind,
        max_iterations: 500,
        function_tolerance: 1e-14,
        parameter_tolerance: 1e-14,
        gradient_tolerance: 1e-12,
        eta: 1e-6,
        ..Default::default()
    };
    let summary = solvers::solve(&mut b.problem, &options).unwrap();
    (b, summary)
}

#[test]
fn bounds_hold_with_manifolds_dogleg_and_schur() {
    for (strategy, dogleg_kind) in STRATEGIES {
        let mut costs = Vec::new();
        for linear_solver in LinearSolverKind::ALL {
            let what = format!("{linear_solver:?}/{strategy:?}/{dogleg_kind:?}");
            let (b, summary) = solve_bounded(linear_solver, strategy, dogleg_kind);
            assert_eq!(
                summary.termination,
                Termination::Convergence,
                "{what}\n{}",
                summary.full_report()
            );
            assert!(summary.final_cost < 0.5 * summary.initial_cost, "{what}");
            if linear_solver.is_schur() {
                assert_eq!(summary.num_eliminated_blocks, 8, "{what}");
            }
            let pose = b.problem.parameter_values(b.pose).unwrap().to_vec();
            let p0 = b.problem.parameter_values(b.points[0]).unwrap().to_vec();
            // Feasible, and both bounds active (the data pull across them).
            assert!(
                pose[2] >= 0.0 && pose[2] < 1e-9,
                "{what}: t_z = {}",
                pose[2]
            );
            assert!(
                p0[0] <= 1.5 && p0[0] > 1.5 - 1e-9,
                "{what}: p0x = {}",
                p0[0]
            );
            let q_norm = pose[3..7].iter().map(|v| v * v).sum::<f64>().sqrt();
            assert!((q_norm - 1.0).abs() < 1e-12);
            costs.push((what, summary.final_cost));
        }
        // Every linear solver (Schur ones included) follows the same projected path.
        let reference = costs[0].1;
        for (what, cost) in &costs {
            assert!(
                (cost - reference).abs() <= 1e-8 * reference,
                "{what}: {cost} vs {reference}"
            );
        }
    }
}

/// All variable values of the bounded problem, block by block.
fn values(b: &Bounded) -> Vec<f64> {
    b.problem
        .variable_parameter_blocks()
        .into_iter()
        .flat_map(|id| b.problem.parameter_values(id).unwrap().to_vec())
        .collect()
}

/// The active-set steps (coordinates on a bound that the gradient or the step pushes outward
/// are held, clipped steps that would increase the model are shortened to the bound) reach the
/// constrained minimum with every strategy and every linear solver, Schur solvers included.
#[test]
fn bounded_solution_satisfies_kkt() {
    let (reference, _) = solve_bounded(
        LinearSolverKind::DenseQr,
        TrustRegionStrategy::LevenbergMarquardt,
        DoglegKind::Traditional,
    );
    let reference = values(&reference);
    for (strategy, dogleg_kind) in STRATEGIES {
        for linear_solver in LinearSolverKind::ALL {
            let (b, summary) = solve_bounded(linear_solver, strategy, dogleg_kind);
            let what = format!("{linear_solver:?}/{strategy:?}/{dogleg_kind:?}");
            // The same constrained minimum as the dense LM reference.
            for (v, r) in values(&b).iter().zip(&reference) {
                assert!((v - r).abs() < 1e-7 * (1.0 + r.abs()), "{what}: {v} vs {r}");
            }
            // KKT: the gradient (tangent space; the decoupled translation step is in the world
            // frame, so its components are the bounded coordinates) pushes against each active
            // bound and vanishes elsewhere.
            let eval = b
                .problem
                .evaluate(&EvaluateOptions {
                    apply_loss: true,
                    residuals: false,
                    gradient: true,
                    jacobian: false,
                    num_threads: 1,
                })
                .unwrap();
            let mut offset = 0;
            for id in b.problem.variable_parameter_blocks() {
                let t = b.problem.parameter_block_tangent_size(id).unwrap();
                for k in 0..t {
                    let g = eval.gradient[offset + k];
                    if id == b.pose && k == 2 {
                        assert!(g > 1e-3, "{what}: ∂f/∂t_z = {g} should push below 0");
                    } else if id == b.points[0] && k == 0 {
                        assert!(g < -1e-3, "{what}: ∂f/∂p0x = {g} should push above 1.5");
                    } else {
                        assert!(
                            g.abs() < 1e-6,
                            "{what}: gradient {g} at {id:?}[{k}]\n{}",
                            summary.full_report()
                        );
                    }
                }
                offset += t;
            }
        }
    }
}

/// A 2-D grid of 2-D blocks with edges to the right and down neighbours (and one anchor):
/// large enough (above the automatic-ordering threshold) that AMD and nested dissection differ.
struct GridEdge {
    d: [f64; 2],
}
impl CostFunctor for GridEdge {
    const NUM_RESIDUALS: usize = 2;
    const PARAMETER_SIZES: &'static [usize] = &[2, 2];
    fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
        r[0] = p[1][0] - p[0][0] - self.d[0] + (p[0][1] * 0.3).sin() * 0.1;
        r[1] = p[1][1] - p[0][1] - self.d[1];
        true
    }
}

fn grid(n: usize) -> (Problem, Vec<ParameterBlockId>) {
    let mut problem = Problem::new();
    let blocks: Vec<_> = (0..n * n)
        .map(|k| problem.add_parameter_block(&[0.01 * k as f64, -0.02 * k as f64]))
        .collect();
    for y in 0..n {
        for x in 0..n {
            let i = y * n + x;
            let f = i as f64;
            for j in [(x + 1 < n).then(|| i + 1), (y + 1 < n).then(|| i + n)]
                .into_iter()
                .flatten()
            {
                problem
                    .add_residual_block(
                        AutoDiffCostFunction::<_, 4>::new(GridEdge {
                            d: [0.3 + 0.1 * f.sin(), -0.2 + 0.05 * f.cos()],
                        }),
                        None,
                        &[blocks[i], blocks[j]],
                    )
                    .unwrap();
            }
        }
    }
    problem.set_constant(blocks[0]).unwrap();
    (problem, blocks)
}

#[test]
fn amd_and_nested_dissection_selected_explicitly_take_the_same_steps() {
    for linear_solver in [
        LinearSolverKind::SparseNormalCholesky,
        LinearSolverKind::SparseSchur,
    ] {
        let mut results = Vec::new();
        for (ordering, name) in [
            (FillReducingOrdering::Amd, "AMD"),
            (FillReducingOrdering::NestedDissection, "nested dissection"),
            (FillReducingOrdering::Automatic, "automatic"),
        ] {
            let (mut problem, blocks) = grid(24);
            let summary = solvers::solve(
                &mut problem,
                &Options {
                    linear_solver,
                    fill_reducing_ordering: ordering,
                    max_iterations: 3,
                    num_threads: 1,
                    ..Default::default()
                },
            )
            .unwrap();
            assert!(
                summary.num_successful_steps >= 2,
                "{}",
                summary.full_report()
            );
            if ordering == FillReducingOrdering::Automatic {
                assert!(
                    summary.ordering.contains("automatic"),
                    "{}",
                    summary.ordering
                );
            } else {
                assert_eq!(summary.ordering, name, "{linear_solver:?}");
            }
            let values: Vec<f64> = blocks
                .iter()
                .flat_map(|&b| problem.parameter_values(b).unwrap().to_vec())
                .collect();
            results.push((name, values, summary.final_cost));
        }
        let (_, reference, cost) = &results[0];
        for (name, values, c) in &results[1..] {
            assert!((c - cost).abs() <= 1e-10 * cost, "{name}: {c} vs {cost}");
            for (a, b) in values.iter().zip(reference) {
                assert!(
                    (a - b).abs() <= 1e-9 * (1.0 + b.abs()),
                    "{name}: {a} vs {b}"
                );
            }
        }
    }
}

/// r = [u − 1, 10 (v − u)], bound v ≥ 2: the constrained minimum is v = 2, u = 201/101.
struct Coupled;
impl CostFunctor for Coupled {
    const NUM_RESIDUALS: usize = 2;
    const PARAMETER_SIZES: &'static [usize] = &[2];
    fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
        r[0] = p[0][0] - 1.0;
        r[1] = (p[0][1] - p[0][0]) * 10.0;
        true
    }
}

#[test]
fn coupled_euclidean_bound_reaches_the_constrained_minimum() {
    for (strategy, dogleg_kind) in STRATEGIES {
        let mut problem = Problem::new();
        let x = problem.add_parameter_block(&[3.0, 3.0]);
        problem
            .add_residual_block(AutoDiffCostFunction::<_, 2>::new(Coupled), None, &[x])
            .unwrap();
        problem.set_lower_bound(x, 1, 2.0).unwrap();
        let summary = solvers::solve(
            &mut problem,
            &Options {
                trust_region_strategy: strategy,
                dogleg_kind,
                max_iterations: 200,
                ..Default::default()
            },
        )
        .unwrap();
        let v = problem.parameter_values(x).unwrap();
        // The first step (Gauss-Newton to (1, 1)) clipped to (1, 2) would increase the model;
        // it is shortened to the bound instead of being rejected as invalid.
        assert_eq!(summary.num_invalid_steps, 0, "{strategy:?}/{dogleg_kind:?}");
        assert_eq!(summary.termination, Termination::Convergence);
        assert!(
            (v[0] - 201.0 / 101.0).abs() < 1e-9 && (v[1] - 2.0).abs() < 1e-12,
            "{strategy:?}/{dogleg_kind:?}: {v:?}\n{}",
            summary.full_report()
        );
    }
}
