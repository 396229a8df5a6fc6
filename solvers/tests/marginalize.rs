//! Marginalisation: exactness on linear-Gaussian problems, SE(3) chains, sliding windows,
//! constant blocks and robust losses.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::VecDeque;

use factorgraph::lie::Se3;
use factorgraph::loss::HuberLoss;
use factorgraph::manifold::Se3Manifold;
use factorgraph::testing::check_cost_function_jacobians;
use factorgraph::value::BlockValue;
use factorgraph::{
    AutoDiffCostFunction, CostFunction, CostFunctor, Jacobians, Manifold, ParameterBlockId,
    Problem, Scalar,
};
use nalgebra::{DMatrix, DVector, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use solvers::{
    marginalize, marginalize_in_place, Covariance, CovarianceAlgorithm, CovarianceOptions,
    MarginalizationOptions, Options, PriorJacobian,
};

// ------------------------------------------------------------------ linear factors

/// r = Σₖ Aₖ xₖ − z.
struct Linear {
    sizes: Vec<usize>,
    a: Vec<Vec<f64>>,
    z: Vec<f64>,
}

impl Linear {
    fn random(rng: &mut ChaCha8Rng, m: usize, sizes: &[usize]) -> Self {
        Self {
            sizes: sizes.to_vec(),
            a: sizes
                .iter()
                .map(|&s| (0..m * s).map(|_| rng.random_range(-1.0..1.0)).collect())
                .collect(),
            z: (0..m).map(|_| rng.random_range(-2.0..2.0)).collect(),
        }
    }
}

impl CostFunction for Linear {
    fn num_residuals(&self) -> usize {
        self.z.len()
    }
    fn parameter_block_sizes(&self) -> &[usize] {
        &self.sizes
    }
    fn evaluate(&self, p: &[&[f64]], r: &mut [f64], jacobians: Option<Jacobians<'_, '_>>) -> bool {
        let m = self.z.len();
        for i in 0..m {
            r[i] = -self.z[i];
            for (k, &s) in self.sizes.iter().enumerate() {
                for j in 0..s {
                    r[i] += self.a[k][i * s + j] * p[k][j];
                }
            }
        }
        if let Some(jac) = jacobians {
            for (k, slot) in jac.iter_mut().enumerate() {
                if let Some(out) = slot.as_deref_mut() {
                    out.copy_from_slice(&self.a[k]);
                }
            }
        }
        true
    }
}

fn tight() -> Options {
    Options {
        max_iterations: 100,
        function_tolerance: 1e-20,
        gradient_tolerance: 1e-20,
        parameter_tolerance: 1e-20,
        ..Default::default()
    }
}

/// [`tight`] starting at the largest radius: on a linear problem the first step is the
/// Gauss–Newton step, exact to round-off. (From a small radius the damping leaves an error of
/// order `1/Δ` in the weak directions until the cost change is below round-off and steps are
/// rejected: about 1e-8 relative here, so two such solves agree only to that.)
fn exact_linear() -> Options {
    Options {
        initial_trust_region_radius: 1e16,
        ..tight()
    }
}

fn dense_cov() -> CovarianceOptions {
    CovarianceOptions {
        algorithm: CovarianceAlgorithm::DenseSvd,
        ..Default::default()
    }
}

/// A random linear chain `x₀ … x_{n−1}` (sizes 2, 3, 2, 3, …) with unary and pairwise factors.
fn linear_chain(rng: &mut ChaCha8Rng, n: usize) -> (Problem, Vec<ParameterBlockId>) {
    let mut problem = Problem::new();
    let mut ids = Vec::new();
    for k in 0..n {
        let size = 2 + k % 2;
        let init: Vec<f64> = (0..size).map(|_| rng.random_range(-1.0..1.0)).collect();
        ids.push(problem.add_parameter_block(&init));
    }
    for k in 0..n {
        let s = 2 + k % 2;
        problem
            .add_residual_block(Linear::random(rng, s, &[s]), None, &[ids[k]])
            .unwrap();
        if k + 1 < n {
            let t = 2 + (k + 1) % 2;
            problem
                .add_residual_block(Linear::random(rng, 3, &[s, t]), None, &[ids[k], ids[k + 1]])
                .unwrap();
        }
        if k + 2 < n {
            let t = 2 + (k + 2) % 2;
            problem
                .add_residual_block(Linear::random(rng, 2, &[s, t]), None, &[ids[k], ids[k + 2]])
                .unwrap();
        }
    }
    (problem, ids)
}

fn assert_close(a: &[f64], b: &[f64], tol: f64, what: &str) {
    assert_eq!(a.len(), b.len(), "{what}: lengths");
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        assert!(
            (x - y).abs() <= tol * (1.0 + y.abs()),
            "{what}[{i}]: {x} vs {y}"
        );
    }
}

/// Solves `full` and `reduced` with `options` and checks that the estimates of `kept` and the
/// covariance blocks `pairs` agree to 1e-9 (a marginalisation of a linear-Gaussian problem is
/// exact).
fn assert_reduced_matches_full(
    full: &mut Problem,
    reduced: &mut Problem,
    kept: &[ParameterBlockId],
    pairs: &[(ParameterBlockId, ParameterBlockId)],
    options: &Options,
) {
    solvers::solve(full, options).unwrap();
    solvers::solve(reduced, options).unwrap();
    for &id in kept {
        assert_close(
            reduced.parameter_values(id).unwrap(),
            full.parameter_values(id).unwrap(),
            1e-9,
            "estimate",
        );
    }
    let cov_full = Covariance::compute(full, pairs, &dense_cov()).unwrap();
    let cov_reduced = Covariance::compute(reduced, pairs, &dense_cov()).unwrap();
    for &(a, b) in pairs {
        assert_close(
            cov_reduced.block(a, b).unwrap().as_slice(),
            cov_full.block(a, b).unwrap().as_slice(),
            1e-9,
            "covariance",
        );
    }
}

#[test]
fn linear_gaussian_marginalization_is_exact() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let (problem, ids) = linear_chain(&mut rng, 7);
    // Marginalise at the (non-optimal) initial estimate: exact for a linear problem.
    let mut reduced = problem.clone();
    let step =
        marginalize_in_place(&mut reduced, &ids[..2], &MarginalizationOptions::default()).unwrap();
    assert_eq!(step.prior.kept_blocks(), &ids[2..4]);
    assert_eq!(step.prior.removed_dimension(), 5);
    assert_eq!(step.prior.tangent_dimension(), 5);
    assert!(step.residual.is_some());
    assert_eq!(reduced.num_parameter_blocks(), 5);

    let pairs: Vec<_> = ids[2..]
        .iter()
        .flat_map(|&a| ids[2..].iter().map(move |&b| (a, b)))
        .collect();
    let mut full = problem.clone();
    assert_reduced_matches_full(&mut full, &mut reduced, &ids[2..], &pairs, &tight());
}

/// A residual block with many rows over many columns (a previous prior's shape) is linearised
/// by one dense product; the marginalisation stays exact.
#[test]
fn dense_row_block_marginalization_is_exact() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let (mut problem, ids) = linear_chain(&mut rng, 8);
    // 40 rows over 2 + 3 + 2 + 3 + 2 columns: 40 · 12² above the dense threshold.
    let dense = Linear::random(&mut rng, 40, &[2, 3, 2, 3, 2]);
    problem
        .add_residual_block(dense, None, &[ids[0], ids[1], ids[4], ids[5], ids[6]])
        .unwrap();
    let mut reduced = problem.clone();
    marginalize_in_place(&mut reduced, &ids[..2], &MarginalizationOptions::default()).unwrap();
    let pairs: Vec<_> = ids[2..].iter().map(|&a| (a, a)).collect();
    let mut full = problem.clone();
    assert_reduced_matches_full(&mut full, &mut reduced, &ids[2..], &pairs, &exact_linear());
}

#[test]
fn linear_repeated_marginalization_composes_priors_exactly() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let n = 12;
    let (problem, ids) = linear_chain(&mut rng, n);
    let mut window = problem.clone();
    for k in 0..n - 3 {
        let step = marginalize_in_place(&mut window, &[ids[k]], &MarginalizationOptions::default())
            .unwrap();
        // The prior always covers the next two states (the chain has edges k→k+1, k→k+2).
        assert_eq!(step.prior.kept_blocks(), &ids[k + 1..k + 3]);
        // Only one prior is alive at a time: the previous one was marginalised into it.
        assert_eq!(window.num_parameter_blocks(), n - k - 1);
    }
    let pairs: Vec<_> = ids[n - 3..].iter().map(|&a| (a, a)).collect();
    let mut full = problem.clone();
    assert_reduced_matches_full(
        &mut full,
        &mut window,
        &ids[n - 3..],
        &pairs,
        &exact_linear(),
    );
}

// ------------------------------------------------------------------ SE(3) factors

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

fn constant_quat<T: Scalar>(q: &[f64; 4]) -> [T; 4] {
    q.map(T::from_f64)
}

/// Relative pose measurement `T_i⁻¹ T_j ≈ (dp, dq)`, isotropic noise.
struct Between {
    dp: [f64; 3],
    dq: [f64; 4],
    sigma_p: f64,
    sigma_q: f64,
}

impl CostFunctor for Between {
    const NUM_RESIDUALS: usize = 6;
    const PARAMETER_SIZES: &'static [usize] = &[7, 7];
    fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
        let (xi, xj) = (p[0], p[1]);
        let qi = quat(xi);
        let qj = quat(xj);
        let d = [xj[0] - xi[0], xj[1] - xi[1], xj[2] - xi[2]];
        let local = rotate(&conj(&qi), d);
        for k in 0..3 {
            r[k] = (local[k] - self.dp[k]) / self.sigma_p;
        }
        let e = qmul(&conj(&constant_quat::<T>(&self.dq)), &qmul(&conj(&qi), &qj));
        let sign = if e[3].value() < 0.0 { -2.0 } else { 2.0 };
        for k in 0..3 {
            r[3 + k] = e[k] * sign / self.sigma_q;
        }
        true
    }
}

/// Absolute pose prior.
struct PosePrior {
    p: [f64; 3],
    q: [f64; 4],
    sigma: f64,
}

impl CostFunctor for PosePrior {
    const NUM_RESIDUALS: usize = 6;
    const PARAMETER_SIZES: &'static [usize] = &[7];
    fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
        let x = p[0];
        for k in 0..3 {
            r[k] = (x[k] - self.p[k]) / self.sigma;
        }
        let e = qmul(&conj(&constant_quat::<T>(&self.q)), &quat(x));
        let sign = if e[3].value() < 0.0 { -2.0 } else { 2.0 };
        for k in 0..3 {
            r[3 + k] = e[k] * sign / self.sigma;
        }
        true
    }
}

fn ground_truth(n: usize) -> Vec<Se3> {
    (0..n)
        .map(|k| {
            let t = k as f64;
            Se3::new(
                UnitQuaternion::from_euler_angles(0.1 * (0.05 * t).sin(), 0.05, 0.03 * t),
                Vector3::new(t * 0.5, (0.1 * t).sin(), 0.02 * t),
            )
        })
        .collect()
}

/// A noisy relative measurement from `a` to `b`.
fn measure(rng: &mut ChaCha8Rng, a: &Se3, b: &Se3, sigma_p: f64, sigma_q: f64) -> Between {
    let rel = a.inverse().compose(b);
    let np = Normal::new(0.0, sigma_p).unwrap();
    let nq = Normal::new(0.0, sigma_q).unwrap();
    let noise = UnitQuaternion::from_scaled_axis(Vector3::new(
        nq.sample(rng),
        nq.sample(rng),
        nq.sample(rng),
    ));
    let q = (rel.rotation * noise).coords;
    Between {
        dp: [
            rel.translation.x + np.sample(rng),
            rel.translation.y + np.sample(rng),
            rel.translation.z + np.sample(rng),
        ],
        dq: [q[0], q[1], q[2], q[3]],
        sigma_p,
        sigma_q,
    }
}

fn measurement_pose(m: &Between) -> Se3 {
    Se3::read(&[
        m.dp[0], m.dp[1], m.dp[2], m.dq[0], m.dq[1], m.dq[2], m.dq[3],
    ])
    .unwrap()
}

fn add_pose(problem: &mut Problem, pose: &Se3) -> ParameterBlockId {
    problem
        .add_parameter_block_on(&pose.to_storage(), Se3Manifold::decoupled())
        .unwrap()
}

fn anchor(problem: &mut Problem, id: ParameterBlockId, pose: &Se3) {
    let v = pose.to_storage();
    let prior = PosePrior {
        p: [v[0], v[1], v[2]],
        q: [v[3], v[4], v[5], v[6]],
        sigma: 0.01,
    };
    problem
        .add_residual_block(AutoDiffCostFunction::<_, 7>::new(prior), None, &[id])
        .unwrap();
}

fn translation_error(a: &[f64], b: &[f64]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Poses with odometry edges `k → k+1` and `k → k+2`, anchored at pose 0.
fn se3_chain(rng: &mut ChaCha8Rng, n: usize) -> (Problem, Vec<ParameterBlockId>) {
    let truth = ground_truth(n);
    let mut problem = Problem::new();
    let mut ids = Vec::new();
    let mut estimate = truth[0];
    for k in 0..n {
        if k > 0 {
            let m = measure(rng, &truth[k - 1], &truth[k], 0.05, 0.02);
            estimate = estimate.compose(&measurement_pose(&m));
            ids.push(add_pose(&mut problem, &estimate));
            problem
                .add_residual_block(
                    AutoDiffCostFunction::<_, 14>::new(m),
                    None,
                    &[ids[k - 1], ids[k]],
                )
                .unwrap();
        } else {
            ids.push(add_pose(&mut problem, &estimate));
            anchor(&mut problem, ids[0], &truth[0]);
        }
        if k >= 2 {
            let m = measure(rng, &truth[k - 2], &truth[k], 0.05, 0.02);
            problem
                .add_residual_block(
                    AutoDiffCostFunction::<_, 14>::new(m),
                    Some(Box::new(HuberLoss::new(1.0))),
                    &[ids[k - 2], ids[k]],
                )
                .unwrap();
        }
    }
    (problem, ids)
}

#[test]
fn se3_chain_marginalize_oldest_matches_full_solution() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let (mut problem, ids) = se3_chain(&mut rng, 8);
    solvers::solve(&mut problem, &tight()).unwrap();
    let full = problem.clone();

    // Marginalise the oldest pose at the solution, perturb the rest, re-solve.
    let step =
        marginalize_in_place(&mut problem, &[ids[0]], &MarginalizationOptions::default()).unwrap();
    assert_eq!(step.prior.kept_blocks(), &ids[1..3]);
    assert_eq!(step.prior.rank(), 12);
    let se3 = Se3Manifold::decoupled();
    for &id in &ids[1..] {
        let x = problem.parameter_values(id).unwrap().to_vec();
        let mut y = x.clone();
        assert!(se3.plus(&x, &[0.05, -0.03, 0.02, 0.01, -0.02, 0.015], &mut y));
        problem.set_parameter_values(id, &y).unwrap();
    }
    solvers::solve(&mut problem, &tight()).unwrap();
    for &id in &ids[1..] {
        let a = problem.parameter_values(id).unwrap();
        let b = full.parameter_values(id).unwrap();
        let mut d = [0.0; 6];
        assert!(se3.minus(a, b, &mut d));
        let err = d.iter().map(|v| v * v).sum::<f64>().sqrt();
        assert!(err < 1e-5, "pose {id:?}: error {err}");
    }
}

#[test]
fn prior_jacobians_are_correct_away_from_the_linearization_point() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let (mut problem, ids) = se3_chain(&mut rng, 5);
    solvers::solve(&mut problem, &tight()).unwrap();
    let prior = marginalize(&problem, &ids[..2], &MarginalizationOptions::default()).unwrap();
    assert_eq!(prior.kept_blocks(), &ids[2..4]);
    let se3 = Se3Manifold::decoupled();
    let mut points = Vec::new();
    for (k, &id) in prior.kept_blocks().iter().enumerate() {
        let x = problem.parameter_values(id).unwrap();
        assert_eq!(prior.linearization_point(k).unwrap(), x);
        let mut y = vec![0.0; 7];
        assert!(se3.plus(x, &[0.1, 0.2, -0.1, 0.3, -0.2, 0.25], &mut y));
        points.push(y);
    }
    let params: Vec<&[f64]> = points.iter().map(|p| p.as_slice()).collect();
    let manifolds = [Some(&se3 as &dyn Manifold), Some(&se3 as &dyn Manifold)];
    let report = check_cost_function_jacobians(&prior, &manifolds, &params, 1e-6);
    assert!(report.ok, "{report}");

    // First-estimate Jacobians are J itself, everywhere.
    let fej = marginalize(
        &problem,
        &ids[..2],
        &MarginalizationOptions {
            prior_jacobian: PriorJacobian::FirstEstimate,
            ..Default::default()
        },
    )
    .unwrap();
    let n = fej.tangent_dimension();
    let rank = fej.num_residuals();
    let mut r = vec![0.0; rank];
    let mut j0 = vec![0.0; rank * 6];
    let mut j1 = vec![0.0; rank * 6];
    {
        let mut jac = [Some(j0.as_mut_slice()), Some(j1.as_mut_slice())];
        assert!(fej.evaluate(&params, &mut r, Some(&mut jac)));
    }
    for i in 0..rank {
        for c in 0..6 {
            assert_eq!(j0[i * 6 + c], fej.sqrt_information()[i * n + c]);
            assert_eq!(j1[i * 6 + c], fej.sqrt_information()[i * n + 6 + c]);
        }
    }
}

#[test]
fn prior_matches_schur_complement_with_constant_blocks_and_losses() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let (mut problem, ids) = se3_chain(&mut rng, 6);
    // Perturb so that the Huber edges are in their robust regime for some residuals.
    let se3 = Se3Manifold::decoupled();
    for &id in &ids[1..] {
        let x = problem.parameter_values(id).unwrap().to_vec();
        let mut y = x.clone();
        let d: Vec<f64> = (0..6).map(|_| rng.random_range(-0.3..0.3)).collect();
        assert!(se3.plus(&x, &d, &mut y));
        problem.set_parameter_values(id, &y).unwrap();
    }
    // A constant block touched by a marginalised residual, and a Euclidean block.
    let landmark = problem.add_parameter_block(&[0.3, -0.2, 1.5]);
    problem
        .add_residual_block(
            Linear::random(&mut rng, 3, &[7, 3]),
            Some(Box::new(HuberLoss::new(0.5))),
            &[ids[1], landmark],
        )
        .unwrap();
    problem.set_constant(ids[2]).unwrap();
    let to_remove = [ids[0], ids[1]];
    let prior = marginalize(&problem, &to_remove, &MarginalizationOptions::default()).unwrap();
    assert!(
        !prior.kept_blocks().contains(&ids[2]),
        "constant block kept"
    );
    assert_eq!(prior.kept_blocks(), &[ids[3], landmark]);

    // Reference: the dense Schur complement of Problem::evaluate's (loss-corrected, tangent)
    // Jacobian restricted to the residuals touching the removed blocks.
    let mut sub = problem.clone();
    let unrelated: Vec<_> = sub
        .residual_block_ids()
        .filter(|&r| {
            !sub.residual_block(r)
                .unwrap()
                .blocks
                .iter()
                .any(|b| to_remove.contains(b))
        })
        .collect();
    for r in unrelated {
        sub.remove_residual_block(r).unwrap();
    }
    let eval = sub
        .evaluate(&factorgraph::EvaluateOptions::with_jacobian())
        .unwrap();
    let columns = sub.variable_parameter_blocks();
    let j = DMatrix::from_row_slice(
        eval.jacobian.rows(),
        eval.jacobian.cols(),
        &factorgraph::csr_to_dense(&eval.jacobian),
    );
    let r = DVector::from_vec(eval.residuals.clone());
    // Column ranges per block.
    let mut offsets = std::collections::HashMap::new();
    let mut o = 0;
    for &c in &columns {
        let t = sub.parameter_block_tangent_size(c).unwrap();
        offsets.insert(c, (o, t));
        o += t;
    }
    let index = |blocks: &[ParameterBlockId]| -> Vec<usize> {
        blocks
            .iter()
            .flat_map(|b| {
                let (o, t) = offsets[b];
                o..o + t
            })
            .collect()
    };
    let mi = index(&to_remove);
    let ni = index(prior.kept_blocks());
    let h = j.transpose() * &j;
    let b = j.transpose() * &r;
    let pick = |rows: &[usize], cols: &[usize]| {
        DMatrix::from_fn(rows.len(), cols.len(), |a, c| h[(rows[a], cols[c])])
    };
    let h_mm_inv = pick(&mi, &mi).try_inverse().unwrap();
    let h_nm = pick(&ni, &mi);
    let schur = pick(&ni, &ni) - &h_nm * &h_mm_inv * h_nm.transpose();
    let bm = DVector::from_fn(mi.len(), |a, _| b[mi[a]]);
    let bn = DVector::from_fn(ni.len(), |a, _| b[ni[a]]);
    let b_star = bn - &h_nm * &h_mm_inv * bm;

    let n = prior.tangent_dimension();
    assert_eq!(n, ni.len());
    let info = DMatrix::from_row_slice(n, n, &prior.information());
    let scale = schur.amax();
    assert!(
        (&info - &schur).amax() < 1e-8 * scale,
        "information differs: {}",
        (&info - &schur).amax()
    );
    let g = DVector::from_vec(prior.gradient_at_linearization_point());
    assert!((&g - &b_star).amax() < 1e-8 * (1.0 + b_star.amax()));

    // The prior's cost at x₀ reproduces r₀ and it is added like any residual block.
    let mut with_prior = problem.clone();
    let kept = prior.kept_blocks().to_vec();
    for id in to_remove {
        with_prior.remove_parameter_block(id).unwrap();
    }
    with_prior
        .add_residual_block(prior.clone(), None, &kept)
        .unwrap();
    assert!(with_prior.evaluate(&Default::default()).is_ok());
}

#[test]
fn sliding_window_keeps_error_bounded_and_prior_dimension_fixed() {
    let n = 200;
    let window_size = 10;
    let truth = ground_truth(n);
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let measurements: Vec<(usize, usize, Between)> = (1..n)
        .flat_map(|k| {
            let mut v = vec![(k - 1, k)];
            if k >= 2 {
                v.push((k - 2, k));
            }
            v
        })
        .map(|(a, b)| {
            let m = measure(&mut rng, &truth[a], &truth[b], 0.05, 0.01);
            (a, b, m)
        })
        .collect();
    let add_edge =
        |problem: &mut Problem, a: ParameterBlockId, b: ParameterBlockId, m: &Between| {
            let m = Between { ..*m };
            problem
                .add_residual_block(AutoDiffCostFunction::<_, 14>::new(m), None, &[a, b])
                .unwrap();
        };
    let options = Options {
        max_iterations: 20,
        ..Default::default()
    };

    // Full batch.
    let mut batch = Problem::new();
    let mut batch_ids = Vec::new();
    for pose in &truth {
        batch_ids.push(add_pose(&mut batch, pose));
    }
    anchor(&mut batch, batch_ids[0], &truth[0]);
    for (a, b, m) in &measurements {
        add_edge(&mut batch, batch_ids[*a], batch_ids[*b], m);
    }
    solvers::solve(&mut batch, &options).unwrap();
    // The decoupled SE(3) tangent's first three coordinates are the world-frame position (what
    // `translation_error` compares): their covariance is the tangent block's top-left 3 × 3.
    let translation_block = |c: &Covariance, id: ParameterBlockId| {
        c.block(id, id)
            .unwrap()
            .fixed_view::<3, 3>(0, 0)
            .into_owned()
    };

    // Sliding window over the same measurements.
    let mut problem = Problem::new();
    let mut window: VecDeque<(usize, ParameterBlockId)> = VecDeque::new();
    let first = add_pose(&mut problem, &truth[0]);
    anchor(&mut problem, first, &truth[0]);
    window.push_back((0, first));
    let mut next_measurement = 0;
    let mut max_error: f64 = 0.0;
    let mut normalized = Vec::new();
    for k in 1..n {
        // Initialise the new pose by odometry from the newest one.
        let (_, newest) = *window.back().unwrap();
        let odom = &measurements
            .iter()
            .find(|(a, b, _)| *a == k - 1 && *b == k)
            .unwrap()
            .2;
        let guess = Se3::read(problem.parameter_values(newest).unwrap())
            .unwrap()
            .compose(&measurement_pose(odom));
        let id = add_pose(&mut problem, &guess);
        window.push_back((k, id));
        while next_measurement < measurements.len() && measurements[next_measurement].1 == k {
            let (a, b, m) = &measurements[next_measurement];
            let find = |i: usize| window.iter().find(|(j, _)| *j == i).map(|(_, id)| *id);
            if let (Some(ia), Some(ib)) = (find(*a), find(*b)) {
                add_edge(&mut problem, ia, ib, m);
            }
            next_measurement += 1;
        }
        solvers::solve(&mut problem, &options).unwrap();
        if window.len() > window_size {
            let (index, oldest) = window.pop_front().unwrap();
            let (window_p, batch_p) = (
                problem.parameter_values(oldest).unwrap(),
                batch.parameter_values(batch_ids[index]).unwrap(),
            );
            let err = translation_error(window_p, batch_p);
            max_error = max_error.max(err);
            // For a linear-Gaussian problem, exact marginalisation makes the window's estimate
            // E[x | data so far] and the batch's E[x | all data]; their difference e has the
            // covariance P_w − P_b ≼ P_w (the information the later data adds), so
            // d² = eᵀ P_w⁻¹ e ≤ eᵀ (P_w − P_b)⁻¹ e, which is χ²(3). (P_w − P_b itself is not
            // usable here: it is ~1e-5 m², below the change of P between the two linearisation
            // points on a trajectory that drifts by metres.)
            let window_covariance =
                Covariance::compute_blocks(&problem, &[oldest], &CovarianceOptions::default())
                    .unwrap();
            let p_w = translation_block(&window_covariance, oldest);
            let e = Vector3::new(
                window_p[0] - batch_p[0],
                window_p[1] - batch_p[1],
                window_p[2] - batch_p[2],
            );
            let d2 = e.dot(&(p_w.try_inverse().unwrap() * e));
            normalized.push(d2);
            let step =
                marginalize_in_place(&mut problem, &[oldest], &MarginalizationOptions::default())
                    .unwrap();
            // Edges k→k+1 and k→k+2: the prior is on the next two poses, full rank.
            assert_eq!(step.prior.kept_blocks().len(), 2);
            assert_eq!(step.prior.tangent_dimension(), 12);
            assert_eq!(step.prior.rank(), 12);
            assert_eq!(problem.num_parameter_blocks(), window_size);
        }
    }
    let (index, newest) = *window.back().unwrap();
    let err = translation_error(
        problem.parameter_values(newest).unwrap(),
        batch.parameter_values(batch_ids[index]).unwrap(),
    );
    max_error = max_error.max(err);
    let drift = translation_error(
        batch.parameter_values(batch_ids[n - 1]).unwrap(),
        &truth[n - 1].to_storage(),
    );
    let max_d2 = normalized.iter().fold(0.0f64, |a, &b| a.max(b));
    let mean_d2 = normalized.iter().sum::<f64>() / normalized.len() as f64;
    eprintln!(
        "sliding window vs batch: max error {max_error:.2e} m, batch drift {drift:.3} m, \
         normalised squared error: max {max_d2:.2e} mean {mean_d2:.2e} over {} poses",
        normalized.len()
    );
    // Each d² is dominated by a χ²(3) variable for a correct marginalisation; over 190 poses
    // the largest stays below 28 with probability ≥ 1 − 190·P(χ²₃ > 28) = 1 − 7e-4
    // (Bonferroni). A prior that lost or double-counted information moves the window by a
    // sizeable fraction of its own uncertainty and fails this.
    assert!(max_d2 < 28.0, "max normalised squared error {max_d2}");
    // The bound above is valid but loose here (the window's covariance is dominated by the
    // drift all window poses share; the sharper eᵀ(P_w − P_b)⁻¹e is not usable: P_w − P_b is
    // ~1e-5 m² and indefinite for most poses, as P changes more between the two linearisation
    // points than the later data reduce it). So the recorded regression bound stays as well:
    // max error 8.5e-3 m, bound 0.05 m = one translation-measurement sigma.
    assert!(max_error < 0.05, "max error {max_error}");
}
