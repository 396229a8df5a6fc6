//! Covariance: sparse Cholesky and dense SVD against the dense inverse of JᵀJ; gauge freedom.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use factorgraph::manifold::Se3Manifold;
use factorgraph::{AutoDiffCostFunction, CostFunctor, ParameterBlockId, Problem, Scalar};
use nalgebra::{DMatrix, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use solvers::{Covariance, CovarianceAlgorithm, CovarianceError, CovarianceOptions};

fn qmul<T: Scalar>(a: &[T; 4], b: &[T; 4]) -> [T; 4] {
    // [x, y, z, w]
    [
        a[3] * b[0] + a[0] * b[3] + a[1] * b[2] - a[2] * b[1],
        a[3] * b[1] - a[0] * b[2] + a[1] * b[3] + a[2] * b[0],
        a[3] * b[2] + a[0] * b[1] - a[1] * b[0] + a[2] * b[3],
        a[3] * b[3] - a[0] * b[0] - a[1] * b[1] - a[2] * b[2],
    ]
}

fn conj<T: Scalar>(q: &[T; 4]) -> [T; 4] {
    [-q[0], -q[1], -q[2], q[3]]
}

fn rotate<T: Scalar>(q: &[T; 4], v: [T; 3]) -> [T; 3] {
    let p = [v[0], v[1], v[2], T::zero()];
    let r = qmul(&qmul(q, &p), &conj(q));
    [r[0], r[1], r[2]]
}

fn quat<T: Scalar>(x: &[T]) -> [T; 4] {
    [x[3], x[4], x[5], x[6]]
}

/// A landmark `l` (world frame) observed in the body frame of pose `x`: `r = R(q)ᵀ(l − p) − z`.
struct Observation {
    z: [f64; 3],
    sigma: f64,
}

impl CostFunctor for Observation {
    const NUM_RESIDUALS: usize = 3;
    const PARAMETER_SIZES: &'static [usize] = &[7, 3];
    fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
        let (x, l) = (p[0], p[1]);
        let q = quat(x);
        let local = rotate(&conj(&q), [l[0] - x[0], l[1] - x[1], l[2] - x[2]]);
        for k in 0..3 {
            r[k] = (local[k] - self.z[k]) / self.sigma;
        }
        true
    }
}

/// 4 poses in a chain and 6 landmarks each seen by every pose, at a perturbed estimate.
fn small_ba(rng: &mut ChaCha8Rng) -> (Problem, Vec<ParameterBlockId>, Vec<ParameterBlockId>) {
    let mut problem = Problem::new();
    let mut poses = Vec::new();
    let truth: Vec<(UnitQuaternion<f64>, Vector3<f64>)> = (0..4)
        .map(|k| {
            let t = k as f64;
            (
                UnitQuaternion::from_euler_angles(0.1 * t, -0.05 * t, 0.2 * t),
                Vector3::new(t, 0.3 * t, -0.1 * t),
            )
        })
        .collect();
    for (q, p) in &truth {
        let c = q.coords;
        let noisy: Vec<f64> = [p.x, p.y, p.z]
            .iter()
            .map(|v| v + rng.random_range(-0.05..0.05))
            .chain([c[0], c[1], c[2], c[3]])
            .collect();
        poses.push(
            problem
                .add_parameter_block_on(&noisy, Se3Manifold::decoupled())
                .unwrap(),
        );
    }
    let mut landmarks = Vec::new();
    for _ in 0..6 {
        let l = Vector3::new(
            rng.random_range(-2.0..4.0),
            rng.random_range(-2.0..2.0),
            rng.random_range(3.0..6.0),
        );
        let id = problem.add_parameter_block(&[l.x + 0.1, l.y - 0.1, l.z]);
        landmarks.push(id);
        for (k, (q, p)) in truth.iter().enumerate() {
            let z = q.inverse() * (l - p);
            problem
                .add_residual_block(
                    AutoDiffCostFunction::<_, 10>::new(Observation {
                        z: [z.x, z.y, z.z],
                        sigma: 0.1,
                    }),
                    None,
                    &[poses[k], id],
                )
                .unwrap();
        }
    }
    (problem, poses, landmarks)
}

/// The dense `JᵀJ` of the problem and each variable block's column range.
fn dense_information(problem: &Problem) -> (DMatrix<f64>, Vec<(ParameterBlockId, usize, usize)>) {
    let eval = problem
        .evaluate(&factorgraph::EvaluateOptions::with_jacobian())
        .unwrap();
    let j = DMatrix::from_row_slice(
        eval.jacobian.rows(),
        eval.jacobian.cols(),
        &factorgraph::csr_to_dense(&eval.jacobian),
    );
    let mut ranges = Vec::new();
    let mut o = 0;
    for id in problem.variable_parameter_blocks() {
        let t = problem.parameter_block_tangent_size(id).unwrap();
        ranges.push((id, o, t));
        o += t;
    }
    (j.transpose() * &j, ranges)
}

fn all_pairs(problem: &Problem) -> Vec<(ParameterBlockId, ParameterBlockId)> {
    let ids: Vec<_> = problem.parameter_block_ids().collect();
    ids.iter()
        .flat_map(|&a| ids.iter().map(move |&b| (a, b)))
        .collect()
}

fn check_against(
    reference: &DMatrix<f64>,
    ranges: &[(ParameterBlockId, usize, usize)],
    c: &Covariance,
) {
    let scale = reference.amax();
    for &(a, oa, ta) in ranges {
        for &(b, ob, tb) in ranges {
            let block = c.block(a, b).unwrap();
            let expected = reference.view((oa, ob), (ta, tb));
            let err = (&block - expected).amax();
            assert!(err < 1e-9 * scale, "block ({a:?}, {b:?}): error {err}");
        }
    }
}

#[test]
fn covariance_matches_dense_inverse_of_jtj() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let (mut problem, poses, _) = small_ba(&mut rng);
    // Gauge: the first pose fixed, and the scale is observable through the landmarks.
    problem.set_constant(poses[0]).unwrap();
    let (h, ranges) = dense_information(&problem);
    let reference = h.clone().try_inverse().unwrap();
    let pairs = all_pairs(&problem);
    for algorithm in [
        CovarianceAlgorithm::SparseCholesky,
        CovarianceAlgorithm::DenseSvd,
    ] {
        let options = CovarianceOptions {
            algorithm,
            ..Default::default()
        };
        let c = Covariance::compute(&problem, &pairs, &options).unwrap();
        assert_eq!(c.rank(), c.dimension());
        assert_eq!(c.dimension(), 3 * 6 + 6 * 3);
        check_against(&reference, &ranges, &c);
        // The constant block has zero covariance; (b, a) is the transpose of (a, b).
        assert_eq!(c.block(poses[0], poses[0]).unwrap(), DMatrix::zeros(6, 6));
        let ab = c.block(poses[1], poses[2]).unwrap();
        let ba = c.block(poses[2], poses[1]).unwrap();
        assert!((ab - ba.transpose()).amax() < 1e-12 * reference.amax());
    }
    // Only the requested blocks are returned.
    let c =
        Covariance::compute_blocks(&problem, &[poses[3]], &CovarianceOptions::default()).unwrap();
    assert!(c.block(poses[3], poses[3]).is_some());
    assert!(c.block(poses[1], poses[3]).is_none());
}

#[test]
fn gauge_deficient_problem_is_reported() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let (problem, poses, _) = small_ba(&mut rng);
    let dimension = 4 * 6 + 6 * 3;
    for algorithm in [
        CovarianceAlgorithm::SparseCholesky,
        CovarianceAlgorithm::DenseSvd,
    ] {
        let options = CovarianceOptions {
            algorithm,
            ..Default::default()
        };
        let err = Covariance::compute_blocks(&problem, &poses, &options).unwrap_err();
        assert_eq!(
            err,
            CovarianceError::RankDeficient {
                rank: dimension - 6,
                dimension
            },
            "{algorithm:?}"
        );
    }
}

#[test]
fn pseudo_inverse_handles_gauge_freedom() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let (problem, _, _) = small_ba(&mut rng);
    let (h, ranges) = dense_information(&problem);
    let reference = h.clone().pseudo_inverse(1e-7 * h.amax()).unwrap();
    let options = CovarianceOptions {
        algorithm: CovarianceAlgorithm::DenseSvd,
        pseudo_inverse: true,
        ..Default::default()
    };
    let c = Covariance::compute(&problem, &all_pairs(&problem), &options).unwrap();
    assert_eq!(c.rank(), c.dimension() - 6);
    let scale = reference.amax();
    for &(a, oa, ta) in &ranges {
        for &(b, ob, tb) in &ranges {
            let err = (c.block(a, b).unwrap() - reference.view((oa, ob), (ta, tb))).amax();
            assert!(err < 1e-6 * scale, "block ({a:?}, {b:?}): error {err}");
        }
    }
}

#[test]
fn unconstrained_and_unknown_blocks_are_errors() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let (mut problem, poses, _) = small_ba(&mut rng);
    problem.set_constant(poses[0]).unwrap();
    let lonely = problem.add_parameter_block(&[1.0]);
    let err =
        Covariance::compute_blocks(&problem, &[lonely], &CovarianceOptions::default()).unwrap_err();
    assert_eq!(err, CovarianceError::UnconstrainedBlock(lonely));
    problem.remove_parameter_block(lonely).unwrap();
    assert!(matches!(
        Covariance::compute_blocks(&problem, &[lonely], &CovarianceOptions::default()),
        Err(CovarianceError::Problem(_))
    ));
}

/// `r = x − y` (unit weight): the least-squares fit of a constant.
struct Sample(f64);
impl CostFunctor for Sample {
    const NUM_RESIDUALS: usize = 1;
    const PARAMETER_SIZES: &'static [usize] = &[1];
    fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
        r[0] = p[0][0] - self.0;
        true
    }
}

#[test]
fn scaled_covariance_is_the_variance_of_the_mean() {
    // Fitting a constant to y: C = (JᵀJ)⁻¹ = 1/N unscaled (Ceres), and σ̂² C = s²/N with the
    // sample variance s² = Σ(y − ȳ)² / (N − 1).
    let ys = [1.0, 2.5, 0.5, 3.0, 2.0, 1.5];
    let n = ys.len() as f64;
    let mut problem = Problem::new();
    let x = problem.add_parameter_block(&[0.0]);
    for &y in &ys {
        problem
            .add_residual_block(AutoDiffCostFunction::<_, 1>::new(Sample(y)), None, &[x])
            .unwrap();
    }
    solvers::solve(&mut problem, &solvers::Options::default()).unwrap();
    let mean = ys.iter().sum::<f64>() / n;
    let s2 = ys.iter().map(|y| (y - mean).powi(2)).sum::<f64>() / (n - 1.0);
    let covariance =
        Covariance::compute(&problem, &[(x, x)], &CovarianceOptions::default()).unwrap();
    assert!((covariance.block(x, x).unwrap()[(0, 0)] - 1.0 / n).abs() < 1e-12);
    assert!((covariance.residual_variance().unwrap() - s2).abs() < 1e-9);
    assert!((covariance.scaled_block(x, x).unwrap()[(0, 0)] - s2 / n).abs() < 1e-9);

    // One residual per parameter: no degrees of freedom left, no scaled form.
    let mut exact = Problem::new();
    let z = exact.add_parameter_block(&[0.0]);
    exact
        .add_residual_block(AutoDiffCostFunction::<_, 1>::new(Sample(1.0)), None, &[z])
        .unwrap();
    let covariance = Covariance::compute(&exact, &[(z, z)], &CovarianceOptions::default()).unwrap();
    assert!(covariance.residual_variance().is_none());
    assert!(covariance.scaled_block(z, z).is_none());
}
