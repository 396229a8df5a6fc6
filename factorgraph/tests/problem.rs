//! Problem building, evaluation and bookkeeping.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use factorgraph::loss::{CauchyLoss, HuberLoss};
use factorgraph::manifold::{QuaternionManifold, Se3Manifold};
use factorgraph::{
    AutoDiffCostFunction, CostFunctor, EvaluateOptions, NumericDiffCostFunction, NumericDiffMethod,
    Problem, ProblemError, Scalar,
};

/// r = [x0·y0 − 1, sin(x1) + y1, x0 + y2²] over blocks x (2), y (3).
struct Mixed;
impl CostFunctor for Mixed {
    const NUM_RESIDUALS: usize = 3;
    const PARAMETER_SIZES: &'static [usize] = &[2, 3];
    fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
        r[0] = p[0][0] * p[1][0] - 1.0;
        r[1] = p[0][1].sin() + p[1][1];
        r[2] = p[0][0] + p[1][2] * p[1][2];
        true
    }
}

/// Transforms a fixed point by a pose stored `[p, q_xyzw]` (the `Se3Manifold` layout) and
/// compares with a target.
struct Rotate;
impl CostFunctor for Rotate {
    const NUM_RESIDUALS: usize = 3;
    const PARAMETER_SIZES: &'static [usize] = &[7];
    fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
        let v = [T::from_f64(1.0), T::from_f64(2.0), T::from_f64(-0.5)];
        let mut out = [T::zero(); 3];
        factorgraph::lie::pose_transform_point(p[0], &v, &mut out);
        for i in 0..3 {
            r[i] = out[i] - [0.3, -0.2, 1.0][i];
        }
        true
    }
}

fn cost_at(problem: &Problem) -> f64 {
    problem
        .evaluate(&EvaluateOptions {
            jacobian: false,
            gradient: false,
            ..Default::default()
        })
        .unwrap()
        .cost
}

#[test]
fn gradient_and_jacobian_match_finite_differences_with_losses_and_manifolds() {
    let mut problem = Problem::new();
    let x = problem.add_parameter_block(&[0.7, -0.3]);
    let y = problem.add_parameter_block(&[1.2, 0.4, -0.8]);
    let q = (0.2f64, -0.4f64, 0.1f64);
    let n = (1.0 + q.0 * q.0 + q.1 * q.1 + q.2 * q.2).sqrt();
    let pose = problem
        .add_parameter_block_on(
            &[0.1, 0.2, 0.3, q.0 / n, q.1 / n, q.2 / n, 1.0 / n],
            Se3Manifold::decoupled(),
        )
        .unwrap();
    problem
        .add_residual_block(
            AutoDiffCostFunction::<_, 5>::new(Mixed),
            Some(Box::new(CauchyLoss::new(0.7))),
            &[x, y],
        )
        .unwrap();
    problem
        .add_residual_block(AutoDiffCostFunction::<_, 5>::new(Mixed), None, &[x, y])
        .unwrap();
    problem
        .add_residual_block(
            AutoDiffCostFunction::<_, 7>::new(Rotate),
            Some(Box::new(HuberLoss::new(0.3))),
            &[pose],
        )
        .unwrap();
    let eval = problem.evaluate(&EvaluateOptions::with_jacobian()).unwrap();
    let columns = problem.variable_parameter_blocks();
    assert_eq!(columns, vec![x, y, pose]);
    assert_eq!(eval.jacobian.cols(), 2 + 3 + 6);
    assert_eq!(eval.gradient.len(), 11);
    // Numeric gradient of the robust cost in the tangent space.
    let manifold = Se3Manifold::decoupled();
    let h = 1e-6;
    let mut col = 0;
    for id in columns {
        let tangent = problem.parameter_block_tangent_size(id).unwrap();
        for k in 0..tangent {
            let original = problem.parameter_values(id).unwrap().to_vec();
            let mut plus = original.clone();
            let mut minus = original.clone();
            let mut delta = vec![0.0; tangent];
            delta[k] = h;
            if id == pose {
                use factorgraph::Manifold;
                manifold.plus(&original, &delta, &mut plus);
                delta[k] = -h;
                manifold.plus(&original, &delta, &mut minus);
            } else {
                plus[k] += h;
                minus[k] -= h;
            }
            problem.set_parameter_values(id, &plus).unwrap();
            let cp = cost_at(&problem);
            problem.set_parameter_values(id, &minus).unwrap();
            let cm = cost_at(&problem);
            problem.set_parameter_values(id, &original).unwrap();
            let numeric = (cp - cm) / (2.0 * h);
            assert!(
                (numeric - eval.gradient[col]).abs() < 1e-6 * (1.0 + numeric.abs()),
                "gradient column {col}: numeric {numeric}, analytic {}",
                eval.gradient[col]
            );
            col += 1;
        }
    }
    // Gradient = Jᵀ r.
    let mut jtr = [0.0; 11];
    for (&v, (row, col)) in eval.jacobian.iter() {
        jtr[col] += v * eval.residuals[row];
    }
    for (a, b) in jtr.iter().zip(&eval.gradient) {
        assert!((a - b).abs() < 1e-12);
    }
}

#[test]
fn constant_blocks_have_no_columns_and_count_in_the_cost() {
    let mut problem = Problem::new();
    let x = problem.add_parameter_block(&[0.7, -0.3]);
    let y = problem.add_parameter_block(&[1.2, 0.4, -0.8]);
    problem
        .add_residual_block(AutoDiffCostFunction::<_, 5>::new(Mixed), None, &[x, y])
        .unwrap();
    let full = problem.evaluate(&EvaluateOptions::with_jacobian()).unwrap();
    problem.set_constant(y).unwrap();
    let reduced = problem.evaluate(&EvaluateOptions::with_jacobian()).unwrap();
    assert_eq!(reduced.jacobian.cols(), 2);
    assert_eq!(full.cost, reduced.cost);
    let dense_full = factorgraph::csr_to_dense(&full.jacobian);
    let dense_reduced = factorgraph::csr_to_dense(&reduced.jacobian);
    for i in 0..3 {
        for j in 0..2 {
            assert_eq!(dense_full[i * 5 + j], dense_reduced[i * 2 + j]);
        }
    }
    problem.set_variable(y).unwrap();
    assert_eq!(
        problem
            .evaluate(&EvaluateOptions::with_jacobian())
            .unwrap()
            .jacobian
            .cols(),
        5
    );
}

#[test]
fn autodiff_and_numeric_diff_give_the_same_evaluation() {
    let build = |numeric: bool| {
        let mut problem = Problem::new();
        let x = problem.add_parameter_block(&[0.7, -0.3]);
        let y = problem.add_parameter_block(&[1.2, 0.4, -0.8]);
        if numeric {
            problem
                .add_residual_block(
                    NumericDiffCostFunction::new(Mixed, NumericDiffMethod::Central),
                    None,
                    &[x, y],
                )
                .unwrap();
        } else {
            problem
                .add_residual_block(AutoDiffCostFunction::<_, 5>::new(Mixed), None, &[x, y])
                .unwrap();
        }
        problem.evaluate(&EvaluateOptions::with_jacobian()).unwrap()
    };
    let (a, n) = (build(false), build(true));
    assert_eq!(a.cost, n.cost);
    for (p, q) in a.jacobian.data().iter().zip(n.jacobian.data()) {
        assert!((p - q).abs() < 1e-8, "{p} vs {q}");
    }
}

#[test]
fn removal_keeps_other_ids_valid_and_detects_stale_ids() {
    let mut problem = Problem::new();
    let a = problem.add_parameter_block(&[1.0, 2.0]);
    let b = problem.add_parameter_block(&[3.0, 4.0, 5.0]);
    let c = problem.add_parameter_block(&[6.0, 7.0]);
    let r = problem
        .add_residual_block(AutoDiffCostFunction::<_, 5>::new(Mixed), None, &[a, b])
        .unwrap();
    problem
        .add_residual_block(AutoDiffCostFunction::<_, 5>::new(Mixed), None, &[c, b])
        .unwrap();
    assert_eq!(problem.num_residual_blocks(), 2);
    problem.remove_parameter_block(a).unwrap();
    assert_eq!(
        problem.num_residual_blocks(),
        1,
        "residuals using a are removed with it"
    );
    assert!(matches!(
        problem.parameter_values(a),
        Err(ProblemError::UnknownParameterBlock(_))
    ));
    assert!(matches!(
        problem.remove_residual_block(r),
        Err(ProblemError::UnknownResidualBlock(_))
    ));
    // The freed slot is reused, but the old id stays invalid.
    let d = problem.add_parameter_block(&[8.0, 9.0]);
    assert_eq!(d.index(), a.index());
    assert!(problem.parameter_values(a).is_err());
    assert_eq!(problem.parameter_values(b).unwrap(), &[3.0, 4.0, 5.0]);
    assert_eq!(problem.parameter_values(c).unwrap(), &[6.0, 7.0]);
    assert_eq!(problem.parameter_values(d).unwrap(), &[8.0, 9.0]);
    // A long sliding window: storage stays bounded and values survive compaction.
    let mut window = std::collections::VecDeque::new();
    for k in 0..5000 {
        window.push_back(problem.add_parameter_block(&[k as f64; 16]));
        if window.len() > 10 {
            let old = window.pop_front().unwrap();
            problem.remove_parameter_block(old).unwrap();
        }
    }
    assert!(
        problem.snapshot().values().len() < 5000 * 16 / 4,
        "removed storage is reclaimed"
    );
    for (i, id) in window.iter().enumerate() {
        assert_eq!(problem.parameter_values(*id).unwrap()[0], (4990 + i) as f64);
    }
    assert_eq!(problem.parameter_values(b).unwrap(), &[3.0, 4.0, 5.0]);
}

#[test]
fn typed_errors_for_bad_input() {
    let mut problem = Problem::new();
    let x = problem.add_parameter_block(&[1.0, 2.0]);
    assert!(matches!(
        problem.add_parameter_block_on(&[1.0, 0.0, 0.0], QuaternionManifold::ceres_wxyz()),
        Err(ProblemError::ManifoldSizeMismatch {
            manifold: 4,
            block: 3
        })
    ));
    assert!(matches!(
        problem.add_residual_block(AutoDiffCostFunction::<_, 5>::new(Mixed), None, &[x, x]),
        Err(ProblemError::WrongBlockSize { index: 1, .. })
    ));
    let y = problem.add_parameter_block(&[1.0, 2.0, 3.0]);
    assert!(problem.set_parameter_values(y, &[1.0]).is_err());
    assert!(matches!(
        problem.set_lower_bound(y, 3, 0.0),
        Err(ProblemError::CoordinateOutOfRange { index: 3, size: 3 })
    ));
    problem
        .set_parameter_values(y, &[1.0, f64::INFINITY, 3.0])
        .unwrap();
    problem
        .add_residual_block(AutoDiffCostFunction::<_, 5>::new(Mixed), None, &[x, y])
        .unwrap();
    assert!(matches!(
        problem.evaluate(&EvaluateOptions::default()),
        Err(ProblemError::NonFiniteValue { index: 1, .. })
    ));
    problem.set_parameter_values(y, &[1.0, 2.0, 3.0]).unwrap();
    problem.set_upper_bound(y, 2, 2.0).unwrap();
    assert!(matches!(
        problem.evaluate(&EvaluateOptions::default()),
        Err(ProblemError::InfeasibleValue { index: 2, .. })
    ));
}

#[test]
fn batch_removal_matches_one_by_one_removal() {
    let build = || {
        let mut problem = Problem::new();
        let xs: Vec<_> = (0..6)
            .map(|k| problem.add_parameter_block(&[k as f64, 1.0]))
            .collect();
        let ys: Vec<_> = (0..6)
            .map(|k| problem.add_parameter_block(&[1.0, k as f64, 2.0]))
            .collect();
        for (k, &x) in xs.iter().enumerate() {
            for &y in &ys[k.saturating_sub(1)..(k + 2).min(ys.len())] {
                problem
                    .add_residual_block(AutoDiffCostFunction::<_, 5>::new(Mixed), None, &[x, y])
                    .unwrap();
            }
        }
        (problem, xs, ys)
    };
    let (mut one, xs, ys) = build();
    let (mut batch, _, _) = build();
    let doomed = [xs[1], ys[4], xs[3], xs[1]];
    for id in [xs[1], ys[4], xs[3]] {
        one.remove_parameter_block(id).unwrap();
    }
    batch.remove_parameter_blocks(&doomed).unwrap();
    assert_eq!(batch.num_parameter_blocks(), one.num_parameter_blocks());
    assert_eq!(batch.num_residual_blocks(), one.num_residual_blocks());
    for id in &doomed {
        assert!(batch.parameter_values(*id).is_err());
    }
    let (a, b) = (
        one.evaluate(&EvaluateOptions::with_jacobian()).unwrap(),
        batch.evaluate(&EvaluateOptions::with_jacobian()).unwrap(),
    );
    assert_eq!(a.cost, b.cost);
    assert_eq!(a.jacobian.data(), b.jacobian.data());
    // An unknown id removes nothing.
    let before = batch.num_residual_blocks();
    assert!(matches!(
        batch.remove_parameter_blocks(&[xs[0], xs[1]]),
        Err(ProblemError::UnknownParameterBlock(_))
    ));
    assert_eq!(batch.num_residual_blocks(), before);
    assert!(batch.parameter_values(xs[0]).is_ok());
}
