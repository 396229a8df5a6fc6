//! Marginalisation and covariance where they can go wrong: every `MarginalizationError` a user
//! can provoke, rank-deficient priors (gauge freedom left in, eigenvalue thresholds), and
//! covariance's `InvalidOption`, `NotPositiveDefinite` and pseudo-inverse paths when sparse
//! Cholesky is asked for. Expected values are closed forms worked out in the comments.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use factorgraph::{
    AutoDiffCostFunction, CostFunction, CostFunctor, Jacobians, Manifold, ParameterBlockId,
    Problem, Scalar,
};
use solvers::{
    marginalize, Covariance, CovarianceAlgorithm, CovarianceError, CovarianceOptions,
    MarginalizationError, MarginalizationOptions,
};

/// r = w · (Σₖ cₖ xₖ − z) over 1-D blocks.
struct Combination {
    c: Vec<f64>,
    z: f64,
    w: f64,
    sizes: Vec<usize>,
}

impl Combination {
    fn new(c: &[f64], z: f64, w: f64) -> Self {
        Self {
            c: c.to_vec(),
            z,
            w,
            sizes: vec![1; c.len()],
        }
    }
}

impl CostFunction for Combination {
    fn num_residuals(&self) -> usize {
        1
    }
    fn parameter_block_sizes(&self) -> &[usize] {
        &self.sizes
    }
    fn evaluate(&self, p: &[&[f64]], r: &mut [f64], jacobians: Option<Jacobians<'_, '_>>) -> bool {
        r[0] = self.w * (self.c.iter().zip(p).map(|(c, x)| c * x[0]).sum::<f64>() - self.z);
        if let Some(j) = jacobians {
            for (k, jk) in j.iter_mut().enumerate() {
                if let Some(jk) = jk.as_deref_mut() {
                    jk[0] = self.w * self.c[k];
                }
            }
        }
        true
    }
}

fn scalar_blocks(problem: &mut Problem, values: &[f64]) -> Vec<ParameterBlockId> {
    values
        .iter()
        .map(|v| problem.add_parameter_block(&[*v]))
        .collect()
}

/// Residual and Jacobian as told (to provoke failures).
struct Broken {
    evaluates: bool,
    residual: f64,
    jacobian: f64,
}
impl CostFunction for Broken {
    fn num_residuals(&self) -> usize {
        1
    }
    fn parameter_block_sizes(&self) -> &[usize] {
        &[1]
    }
    fn evaluate(&self, _: &[&[f64]], r: &mut [f64], jacobians: Option<Jacobians<'_, '_>>) -> bool {
        r[0] = self.residual;
        if let Some(j) = jacobians {
            if let Some(j0) = j[0].as_deref_mut() {
                j0[0] = self.jacobian;
            }
        }
        self.evaluates
    }
}

/// A 1-D Euclidean manifold whose plus-Jacobian cannot be evaluated.
#[derive(Debug)]
struct NoJacobian;
impl Manifold for NoJacobian {
    fn ambient_size(&self) -> usize {
        1
    }
    fn tangent_size(&self) -> usize {
        1
    }
    fn plus(&self, x: &[f64], delta: &[f64], out: &mut [f64]) -> bool {
        out[0] = x[0] + delta[0];
        true
    }
    fn plus_jacobian(&self, _: &[f64], _: &mut [f64]) -> bool {
        false
    }
    fn minus(&self, y: &[f64], x: &[f64], out: &mut [f64]) -> bool {
        out[0] = y[0] - x[0];
        true
    }
    fn minus_jacobian(&self, _: &[f64], j: &mut [f64]) -> bool {
        j[0] = 1.0;
        true
    }
}

#[test]
fn every_marginalization_error_a_user_can_provoke() {
    let options = MarginalizationOptions::default();

    // Problem: a stale id (its block was removed).
    let mut problem = Problem::new();
    let ids = scalar_blocks(&mut problem, &[1.0, 2.0]);
    problem
        .add_residual_block(Combination::new(&[1.0, -1.0], 0.0, 1.0), None, &ids)
        .unwrap();
    problem.remove_parameter_block(ids[1]).unwrap();
    assert!(matches!(
        marginalize(&problem, &[ids[1]], &options),
        Err(MarginalizationError::Problem(_))
    ));

    // InvalidOption: negative, NaN or infinite tolerances.
    for bad in [
        MarginalizationOptions {
            relative_eigenvalue_tolerance: -1e-10,
            ..Default::default()
        },
        MarginalizationOptions {
            relative_eigenvalue_tolerance: f64::NAN,
            ..Default::default()
        },
        MarginalizationOptions {
            min_eigenvalue: f64::INFINITY,
            ..Default::default()
        },
    ] {
        assert!(matches!(
            marginalize(&problem, &[ids[0]], &bad),
            Err(MarginalizationError::InvalidOption(_))
        ));
    }

    // EvaluationFailed: the cost function says no, or returns a non-finite residual; the error
    // names the residual block.
    for (evaluates, residual) in [(false, 0.0), (true, f64::NAN)] {
        let mut problem = Problem::new();
        let x = problem.add_parameter_block(&[1.0]);
        let r = problem
            .add_residual_block(
                Broken {
                    evaluates,
                    residual,
                    jacobian: 1.0,
                },
                None,
                &[x],
            )
            .unwrap();
        assert_eq!(
            marginalize(&problem, &[x], &options).unwrap_err(),
            MarginalizationError::EvaluationFailed(r)
        );
    }

    // NonFinite: a finite residual with an infinite Jacobian.
    let mut problem = Problem::new();
    let x = problem.add_parameter_block(&[1.0]);
    problem
        .add_residual_block(
            Broken {
                evaluates: true,
                residual: 1.0,
                jacobian: f64::INFINITY,
            },
            None,
            &[x],
        )
        .unwrap();
    assert_eq!(
        marginalize(&problem, &[x], &options).unwrap_err(),
        MarginalizationError::NonFinite
    );

    // ManifoldFailed: the manifold's plus-Jacobian fails; the error names the block (kept or
    // removed).
    for failing in [0, 1] {
        let mut problem = Problem::new();
        let a = problem.add_parameter_block(&[1.0]);
        let b = problem.add_parameter_block(&[2.0]);
        let blocks = [a, b];
        problem.set_manifold(blocks[failing], NoJacobian).unwrap();
        problem
            .add_residual_block(Combination::new(&[1.0, -1.0], 0.0, 1.0), None, &[a, b])
            .unwrap();
        assert_eq!(
            marginalize(&problem, &[a], &options).unwrap_err(),
            MarginalizationError::ManifoldFailed(blocks[failing])
        );
    }
    // (`Decomposition` wraps a failure of faer's symmetric eigen-decomposition, which does not
    // fail on the finite matrices that reach it: not provoked here.)
}

#[test]
fn gauge_freedom_left_in_gives_a_rank_deficient_prior_that_keeps_the_gauge() {
    // m, n₁, n₂ ∈ ℝ² (as three pairs of 1-D blocks), relative edges m − nᵢ = dᵢ, no anchor.
    // H over [m, n₁, n₂] per axis: [[2, −1, −1], [−1, 1, 0], [−1, 0, 1]];
    // H* = H_nn − H_nm H_mm⁻¹ H_mn = I − ½ [[1, 1], [1, 1]] = ½ [[1, −1], [−1, 1]] per axis:
    // rank 1 per axis (2 of 4), the common translation of n₁, n₂ is its null space.
    let mut problem = Problem::new();
    let m = scalar_blocks(&mut problem, &[0.1, -0.2]);
    let n1 = scalar_blocks(&mut problem, &[1.0, 0.5]);
    let n2 = scalar_blocks(&mut problem, &[-0.7, 2.0]);
    for axis in 0..2 {
        for (n, d) in [(&n1, 0.3), (&n2, -0.4)] {
            problem
                .add_residual_block(
                    Combination::new(&[1.0, -1.0], d, 1.0),
                    None,
                    &[m[axis], n[axis]],
                )
                .unwrap();
        }
    }
    let prior = marginalize(&problem, &m, &MarginalizationOptions::default()).unwrap();
    assert_eq!(prior.tangent_dimension(), 4);
    assert_eq!(prior.removed_dimension(), 2);
    assert_eq!(prior.rank(), 2);
    let kept = prior.kept_blocks().to_vec();
    let info = prior.information();
    let index = |id: ParameterBlockId| kept.iter().position(|k| *k == id).unwrap();
    for axis_a in 0..2 {
        for axis_b in 0..2 {
            for (p, q, expected) in [
                (n1[axis_a], n1[axis_b], 0.5),
                (n2[axis_a], n2[axis_b], 0.5),
                (n1[axis_a], n2[axis_b], -0.5),
            ] {
                let expected = if axis_a == axis_b { expected } else { 0.0 };
                let v = info[index(p) * 4 + index(q)];
                assert!((v - expected).abs() < 1e-12, "H*[{p:?}, {q:?}] = {v}");
            }
        }
    }
    // The prior's residual is invariant under the gauge (a common shift of n₁ and n₂).
    let evaluate = |shift: f64| {
        let values: Vec<Vec<f64>> = kept
            .iter()
            .map(|&id| vec![problem.parameter_values(id).unwrap()[0] + shift])
            .collect();
        let params: Vec<&[f64]> = values.iter().map(|v| v.as_slice()).collect();
        let mut r = vec![0.0; prior.num_residuals()];
        assert!(prior.evaluate(&params, &mut r, None));
        r
    };
    let (r0, r1) = (evaluate(0.0), evaluate(3.7));
    for (a, b) in r0.iter().zip(&r1) {
        assert!((a - b).abs() < 1e-12, "{r0:?} vs {r1:?}");
    }
}

#[test]
fn singular_block_to_remove_is_pseudo_inverted() {
    // Removed m ∈ ℝ² seen only through s = m₀ + m₁ (H_mm singular), kept n:
    // r₁ = s − n, r₂ = ½ s + n − 1. In (m₀, m₁, n): H_mm = 1.25 [[1, 1], [1, 1]],
    // H_mm⁺ = ⅕ [[1, 1], [1, 1]], H_mn = [−½, −½]ᵀ, H_nn = 2:
    // H* = 2 − [−½, −½] H_mm⁺ [−½, −½]ᵀ = 2 − 0.2 = 1.8 (the Schur complement in (s, n) too).
    // At m = (0.3, 0.4), n = 0.2: r = (0.5, −0.45), b_s = 0.275, b_n = −0.95,
    // b* = b_n − H_ns H_ss⁻¹ b_s = −0.95 + 0.5 · 0.275 / 1.25 = −0.84.
    let mut problem = Problem::new();
    let m = scalar_blocks(&mut problem, &[0.3, 0.4]);
    let n = problem.add_parameter_block(&[0.2]);
    problem
        .add_residual_block(
            Combination::new(&[1.0, 1.0, -1.0], 0.0, 1.0),
            None,
            &[m[0], m[1], n],
        )
        .unwrap();
    problem
        .add_residual_block(
            Combination::new(&[0.5, 0.5, 1.0], 1.0, 1.0),
            None,
            &[m[0], m[1], n],
        )
        .unwrap();
    let prior = marginalize(&problem, &m, &MarginalizationOptions::default()).unwrap();
    assert_eq!(prior.rank(), 1);
    assert!(
        (prior.information()[0] - 1.8).abs() < 1e-12,
        "{:?}",
        prior.information()
    );
    let g = prior.gradient_at_linearization_point()[0];
    assert!((g + 0.84).abs() < 1e-12, "{g}");
    assert!(prior.sqrt_information().iter().all(|v| v.is_finite()));
}

#[test]
fn marginalizing_a_relative_constraint_alone_gives_an_empty_prior() {
    // Residuals that only touch m carry no information on n once m is eliminated:
    // r = m₀ + m₁ − n alone gives H* = 1 − 1 = 0 (the anchor on n is not linearised: it does
    // not touch a removed block).
    let mut problem = Problem::new();
    let m = scalar_blocks(&mut problem, &[0.3, 0.4]);
    let n = problem.add_parameter_block(&[0.2]);
    problem
        .add_residual_block(
            Combination::new(&[1.0, 1.0, -1.0], 0.0, 1.0),
            None,
            &[m[0], m[1], n],
        )
        .unwrap();
    problem
        .add_residual_block(Combination::new(&[1.0], 0.0, 1.0), None, &[n])
        .unwrap();
    let prior = marginalize(&problem, &m, &MarginalizationOptions::default()).unwrap();
    assert_eq!(prior.rank(), 0);
    assert!(prior.is_empty());
}

/// The kept block's information, with eigenvalues λ₁ ≫ λ₂, to exercise the thresholds.
///
/// Removed m (1-D) with an anchor r = m − 1, kept n ∈ ℝ² with r = [n₀ − m, ε(n₁ − m)], ε = 1e-3.
/// H_mm = 2 + ε², H_mn = [−1, −ε²], H_nn = diag(1, ε²):
/// H* = diag(1, ε²) − [1, ε²]ᵀ[1, ε²] / (2 + ε²).
fn thresholds_problem() -> (Problem, ParameterBlockId, [[f64; 2]; 2]) {
    let eps: f64 = 1e-3;
    let mut problem = Problem::new();
    let m = problem.add_parameter_block(&[0.5]);
    let n = problem.add_parameter_block(&[0.1, 0.2]);
    /// r = [n₀ − m, ε(n₁ − m)].
    struct Edge(f64);
    impl CostFunctor for Edge {
        const NUM_RESIDUALS: usize = 2;
        const PARAMETER_SIZES: &'static [usize] = &[1, 2];
        fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
            r[0] = p[1][0] - p[0][0];
            r[1] = (p[1][1] - p[0][0]) * self.0;
            true
        }
    }
    problem
        .add_residual_block(Combination::new(&[1.0], 1.0, 1.0), None, &[m])
        .unwrap();
    problem
        .add_residual_block(AutoDiffCostFunction::<_, 3>::new(Edge(eps)), None, &[m, n])
        .unwrap();
    let e2 = eps * eps;
    let d = 2.0 + e2;
    let h = [[1.0 - 1.0 / d, -e2 / d], [-e2 / d, e2 - e2 * e2 / d]];
    (problem, m, h)
}

/// Eigenvalues (ascending) and the unit eigenvector of the larger one, of a symmetric 2 × 2.
fn eigen2(h: [[f64; 2]; 2]) -> ([f64; 2], [f64; 2]) {
    let (a, b, c) = (h[0][0], h[0][1], h[1][1]);
    let mean = 0.5 * (a + c);
    let radius = (0.25 * (a - c).powi(2) + b * b).sqrt();
    let big = mean + radius;
    // The smaller one from the determinant (no cancellation).
    let small = (a * c - b * b) / big;
    // (A − λ₁I) v = 0 from the second row: v = (λ₁ − c, b) (no cancellation for λ₁ ≫ c).
    let v = [big - c, b];
    let norm = (v[0] * v[0] + v[1] * v[1]).sqrt();
    ([small, big], [v[0] / norm, v[1] / norm])
}

#[test]
fn eigenvalue_thresholds_drop_the_weak_direction() {
    let (problem, m, h) = thresholds_problem();
    let ([small, big], v) = eigen2(h);
    // λ₂ ≈ ε² − (ε²/d)²/(1 − 1/d) ≈ 1e-6, λ₁ ≈ ½: λ₂/λ₁ ≈ 2e-6.
    assert!(small > 0.0 && small < 1e-5 * big);
    // Default thresholds (relative 1e-10): both directions kept, H* reproduced.
    let prior = marginalize(&problem, &[m], &MarginalizationOptions::default()).unwrap();
    assert_eq!(prior.rank(), 2);
    let info = prior.information();
    for r in 0..2 {
        for c in 0..2 {
            assert!(
                (info[r * 2 + c] - h[r][c]).abs() < 1e-14,
                "{info:?} vs {h:?}"
            );
        }
    }
    // A relative tolerance above λ₂/λ₁, or an absolute one above λ₂: only λ₁ v vᵀ is left.
    for options in [
        MarginalizationOptions {
            relative_eigenvalue_tolerance: 1e-4,
            ..Default::default()
        },
        MarginalizationOptions {
            min_eigenvalue: 10.0 * small,
            ..Default::default()
        },
    ] {
        let prior = marginalize(&problem, &[m], &options).unwrap();
        assert_eq!(prior.rank(), 1, "{options:?}");
        let info = prior.information();
        for r in 0..2 {
            for c in 0..2 {
                let expected = big * v[r] * v[c];
                assert!((info[r * 2 + c] - expected).abs() < 1e-12, "{info:?}");
            }
        }
    }
    // A threshold above both: an empty prior.
    let prior = marginalize(
        &problem,
        &[m],
        &MarginalizationOptions {
            min_eigenvalue: 2.0 * big,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(prior.rank(), 0);
    assert!(prior.is_empty());
}

/// Two 1-D blocks tied only by b − a = 1 (σ = ½): gauge freedom along (1, 1).
fn gauge_problem() -> (Problem, [ParameterBlockId; 2]) {
    let mut problem = Problem::new();
    let a = problem.add_parameter_block(&[0.0]);
    let b = problem.add_parameter_block(&[1.0]);
    problem
        .add_residual_block(Combination::new(&[-1.0, 1.0], 1.0, 2.0), None, &[a, b])
        .unwrap();
    (problem, [a, b])
}

#[test]
fn covariance_option_and_rank_errors_under_sparse_cholesky() {
    let (problem, [a, b]) = gauge_problem();
    for bad in [-1.0, f64::NAN, f64::INFINITY] {
        let options = CovarianceOptions {
            null_space_tolerance: bad,
            ..Default::default()
        };
        assert!(matches!(
            Covariance::compute(&problem, &[(a, b)], &options),
            Err(CovarianceError::InvalidOption(_))
        ));
    }
    // JᵀJ = 4 [[1, −1], [−1, 1]] is singular: the rank is diagnosed densely…
    let sparse = CovarianceOptions {
        algorithm: CovarianceAlgorithm::SparseCholesky,
        ..Default::default()
    };
    assert_eq!(
        Covariance::compute(&problem, &[(a, a)], &sparse).unwrap_err(),
        CovarianceError::RankDeficient {
            rank: 1,
            dimension: 2
        }
    );
    // …unless the problem is too large for the dense diagnosis.
    let no_dense = CovarianceOptions {
        dense_rank_max_dimension: 1,
        ..sparse.clone()
    };
    assert_eq!(
        Covariance::compute(&problem, &[(a, a)], &no_dense).unwrap_err(),
        CovarianceError::NotPositiveDefinite { dimension: 2 }
    );
    // A block used by no residual.
    let mut lonely = problem.clone();
    let c = lonely.add_parameter_block(&[3.0]);
    assert_eq!(
        Covariance::compute(&lonely, &[(c, c)], &sparse).unwrap_err(),
        CovarianceError::UnconstrainedBlock(c)
    );
}

#[test]
fn covariance_pseudo_inverse_when_sparse_cholesky_is_asked_for() {
    // JᵀJ = 4 [[1, −1], [−1, 1]] = λ v vᵀ with λ = 8, v = (1, −1)/√2:
    // (JᵀJ)⁺ = v vᵀ / 8 = (1/16) [[1, −1], [−1, 1]].
    let (problem, [a, b]) = gauge_problem();
    let options = CovarianceOptions {
        algorithm: CovarianceAlgorithm::SparseCholesky,
        pseudo_inverse: true,
        ..Default::default()
    };
    let covariance = Covariance::compute(&problem, &[(a, a), (a, b), (b, b)], &options).unwrap();
    assert_eq!(covariance.rank(), 1);
    assert_eq!(covariance.dimension(), 2);
    for (p, q, expected) in [(a, a, 1.0), (a, b, -1.0), (b, a, -1.0), (b, b, 1.0)] {
        let v = covariance.block(p, q).unwrap()[(0, 0)];
        assert!((v - expected / 16.0).abs() < 1e-15, "C[{p:?}, {q:?}] = {v}");
    }
    // With the gauge fixed (a constant), the ordinary inverse: C_bb = σ² = ¼.
    let mut fixed = problem.clone();
    fixed.set_constant(a).unwrap();
    let covariance = Covariance::compute(&fixed, &[(b, b), (a, b)], &options).unwrap();
    assert!((covariance.block(b, b).unwrap()[(0, 0)] - 0.25).abs() < 1e-15);
    assert_eq!(covariance.block(a, b).unwrap()[(0, 0)], 0.0);
    assert!(Covariance::compute(&fixed, &[(b, b)], &CovarianceOptions::default()).is_ok());
}
