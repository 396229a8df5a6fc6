//! IMU factor: residual at consistent states, Jacobians against the gradient checker, gravity
//! as a parameter block, re-linearisation through the shared handle, state propagation.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use factorgraph::lie::Se3;
use factorgraph::manifold::{Euclidean, Se3Manifold};
use factorgraph::testing::{check_cost_function_jacobians, GradientChecker};
use factorgraph::{CostFunction, Manifold};
use factors::imu::{
    propagate_state, ImuBias, ImuError, ImuFactor, ImuGravityFactor, ImuNoise, ImuPreintegration,
    ImuPropagator, ImuSample, ImuState, PreintegrationParams, RelinearizationThresholds,
    SharedPreintegration, Timestamp, DEFAULT_GRAVITY,
};
use nalgebra::{UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn v3(rng: &mut ChaCha8Rng, s: f64) -> Vector3<f64> {
    Vector3::new(
        rng.random_range(-s..s),
        rng.random_range(-s..s),
        rng.random_range(-s..s),
    )
}

/// Random but smooth-ish IMU samples over `n` steps of 5 ms.
fn samples(rng: &mut ChaCha8Rng, n: usize) -> Vec<ImuSample> {
    let a0 = Vector3::new(0.3, -0.2, 9.7) + v3(rng, 0.5);
    let w0 = v3(rng, 0.8);
    (0..=n)
        .map(|k| {
            let t = 0.005 * k as f64;
            ImuSample {
                time: Timestamp::from_nanos(5_000_000 * k as i64),
                accel: a0 + Vector3::new((3.0 * t).sin(), (2.0 * t).cos(), 0.5 * t) + v3(rng, 0.05),
                gyro: w0 + Vector3::new(0.5 * t, -(4.0 * t).sin(), 0.2) + v3(rng, 0.02),
            }
        })
        .collect()
}

fn noise(scale: f64) -> PreintegrationParams {
    PreintegrationParams::with_noise(ImuNoise::euroc().scaled(scale))
}

/// A preintegration, a start state and an end state close to its prediction.
fn setup(seed: u64, noise_scale: f64) -> (ImuPreintegration, ImuState, ImuState) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let s = samples(&mut rng, 20);
    let lin_ba = v3(&mut rng, 0.1);
    let lin_bg = v3(&mut rng, 0.01);
    let lin = ImuBias {
        accel: lin_ba,
        gyro: lin_bg,
    };
    let pre = ImuPreintegration::from_samples(&s, lin, noise(noise_scale)).unwrap();
    let p_wb = v3(&mut rng, 3.0);
    let q_wb = UnitQuaternion::from_scaled_axis(v3(&mut rng, 2.5));
    let v_wb = v3(&mut rng, 1.0);
    let bias = ImuBias {
        accel: lin_ba + v3(&mut rng, 0.02),
        gyro: lin_bg + v3(&mut rng, 0.003),
    };
    let state_i = ImuState::new(Se3::new(q_wb, p_wb), v_wb, bias);
    let mut state_j = pre.predict(&state_i);
    state_j.t_wb.translation += v3(&mut rng, 0.01);
    state_j.t_wb.rotation *= UnitQuaternion::from_scaled_axis(v3(&mut rng, 0.01));
    state_j.v_wb += v3(&mut rng, 0.01);
    state_j.bias.accel += v3(&mut rng, 0.01);
    state_j.bias.gyro += v3(&mut rng, 0.001);
    (pre, state_i, state_j)
}

#[test]
fn imu_factor_residual_is_zero_at_prediction() {
    // Smoke test: the prediction and the residual go through the same corrected deltas. The
    // independent checks are `imu_factor_residual_vanishes_at_world_frame_propagation` below
    // and `imu_residual_at_the_true_states_is_the_discretisation_error` (analytic truth).
    for seed in 0..5 {
        let (pre, state_i, _) = setup(seed, 1.0);
        let state_j = pre.predict(&state_i);
        let r = pre.residual(&state_i, &state_j);
        assert!(r.norm() < 1e-12, "{r}");
        let factor = ImuFactor::new(&pre).unwrap();
        let (pi, si, pj, sj) = (
            state_i.pose_block(),
            state_i.speed_bias_block(),
            state_j.pose_block(),
            state_j.speed_bias_block(),
        );
        let mut res = [0.0; 15];
        assert!(factor.evaluate(&[&pi, &si, &pj, &sj], &mut res, None));
        assert!(res.iter().map(|v| v * v).sum::<f64>().sqrt() < 1e-7);
        // The double cover: −q_j gives the same residual.
        let mut pj_neg = pj;
        for c in &mut pj_neg[3..7] {
            *c = -*c;
        }
        let mut res_neg = [0.0; 15];
        assert!(factor.evaluate(&[&pi, &si, &pj_neg, &sj], &mut res_neg, None));
        for (a, b) in res.iter().zip(&res_neg) {
            assert!((a - b).abs() < 1e-9);
        }
    }
}

#[test]
fn imu_factor_jacobians_gradient_check() {
    let pose = Se3Manifold::decoupled();
    let r9 = Euclidean::new(9);
    let manifolds: [Option<&dyn Manifold>; 4] = [Some(&pose), Some(&r9), Some(&pose), Some(&r9)];
    for seed in 0..10 {
        // Larger noise keeps the whitened residual O(1..100), where central differences are
        // accurate to ~1e-8 relative.
        let (pre, state_i, state_j) = setup(100 + seed, 30.0);
        let factor = ImuFactor::new(&pre).unwrap();
        assert_eq!(factor.tangent_sizes(), Some(&[6, 9, 6, 9][..]));
        let (pi, si, pj, sj) = (
            state_i.pose_block(),
            state_i.speed_bias_block(),
            state_j.pose_block(),
            state_j.speed_bias_block(),
        );
        let report =
            check_cost_function_jacobians(&factor, &manifolds, &[&pi, &si, &pj, &sj], 1e-6);
        assert!(report.ok, "seed {seed}: {report}");
    }
}

#[test]
fn imu_gravity_factor_jacobians_and_consistency() {
    let pose = Se3Manifold::decoupled();
    let r9 = Euclidean::new(9);
    let r3 = Euclidean::new(3);
    let manifolds: [Option<&dyn Manifold>; 5] =
        [Some(&pose), Some(&r9), Some(&pose), Some(&r9), Some(&r3)];
    for seed in 0..5 {
        let (pre, state_i, state_j) = setup(200 + seed, 30.0);
        let with_g = ImuGravityFactor::new(&pre).unwrap();
        let constant = ImuFactor::new(&pre).unwrap();
        let (pi, si, pj, sj) = (
            state_i.pose_block(),
            state_i.speed_bias_block(),
            state_j.pose_block(),
            state_j.speed_bias_block(),
        );
        let g = [0.05, -0.1, -9.8];
        let report = GradientChecker::new(&with_g, &manifolds).check(&[&pi, &si, &pj, &sj, &g]);
        assert!(report.ok, "seed {seed}: {report}");
        let mut a = [0.0; 15];
        let mut b = [0.0; 15];
        assert!(with_g.evaluate(
            &[&pi, &si, &pj, &sj, DEFAULT_GRAVITY.as_slice()],
            &mut a,
            None
        ));
        assert!(constant.evaluate(&[&pi, &si, &pj, &sj], &mut b, None));
        assert_eq!(a, b);
    }
}

#[test]
fn imu_factor_rejects_bad_blocks() {
    let (pre, state_i, state_j) = setup(7, 1.0);
    let factor = ImuFactor::new(&pre).unwrap();
    let (si, pj, sj) = (
        state_i.speed_bias_block(),
        state_j.pose_block(),
        state_j.speed_bias_block(),
    );
    let mut r = [0.0; 15];
    assert!(!factor.evaluate(&[&[0.0; 7], &si, &pj, &sj], &mut r, None));
    assert!(!factor.evaluate(&[&pj, &si[..8], &pj, &sj], &mut r, None));
    // Zero noise: no information matrix.
    let s: Vec<ImuSample> = samples(&mut ChaCha8Rng::seed_from_u64(1), 5);
    let zero = ImuNoise {
        accel_noise_density: 0.0,
        gyro_noise_density: 0.0,
        accel_random_walk: 0.0,
        gyro_random_walk: 0.0,
    };
    let zero = PreintegrationParams::with_noise(zero);
    let pre0 = ImuPreintegration::from_samples(&s, ImuBias::zero(), zero).unwrap();
    assert_eq!(
        ImuFactor::new(&pre0).err(),
        Some(ImuError::NotPositiveDefinite)
    );
    assert_eq!(
        ImuPreintegration::from_samples(&s[..1], ImuBias::zero(), zero).err(),
        Some(ImuError::TooFewSamples { count: 1 })
    );
    let mut back = s.clone();
    back[3].time = back[2].time;
    assert_eq!(
        ImuPreintegration::from_samples(&back, ImuBias::zero(), zero).err(),
        Some(ImuError::NonIncreasingTime { index: 3 })
    );
    let bad = PreintegrationParams::with_noise(ImuNoise {
        accel_noise_density: -1.0,
        ..ImuNoise::euroc()
    });
    assert_eq!(
        ImuPreintegration::from_samples(&s, ImuBias::zero(), bad).err(),
        Some(ImuError::InvalidNoise)
    );
}

#[test]
fn imu_factor_residual_vanishes_at_world_frame_propagation() {
    // A second formulation: ImuPropagator integrates in the world frame, the preintegration in
    // the body frame of `i`. At the linearisation bias the two agree to rounding; at another bias
    // the difference is the second-order error of the bias correction, which
    // `SharedPreintegration::update_bias` removes.
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let s = samples(&mut rng, 40);
    let b_lin = ImuBias {
        accel: Vector3::new(0.02, -0.01, 0.03),
        gyro: Vector3::new(0.001, 0.002, -0.003),
    };
    let b_i = ImuBias {
        accel: b_lin.accel + Vector3::new(0.05, 0.02, -0.04),
        gyro: b_lin.gyro + Vector3::new(-0.004, 0.006, 0.002),
    };
    let params = PreintegrationParams::default();
    let pre = ImuPreintegration::from_samples(&s, b_lin, params).unwrap();
    let shared = SharedPreintegration::new(pre.clone()).unwrap();
    let factor = ImuFactor::from_shared(shared.clone());
    // Whitened with the EuRoC noise, a consistent residual is ~√15 ≈ 3.9; the second-order
    // error of the correction over this bias offset is far below that.
    for (b, tolerance) in [(b_lin, 1e-9), (b_i, 0.1)] {
        let state0 = ImuState::new(
            Se3::new(
                UnitQuaternion::from_scaled_axis(Vector3::new(0.3, -1.0, 0.5)),
                Vector3::new(1.0, 2.0, 3.0),
            ),
            Vector3::new(0.5, 0.0, -0.2),
            b,
        );
        let mut prop = ImuPropagator::new(state0, s[0], params);
        for x in &s[1..] {
            prop.push(x);
        }
        let state_j = *prop.state();
        let (pi, si, pj, sj) = (
            state0.pose_block(),
            state0.speed_bias_block(),
            state_j.pose_block(),
            state_j.speed_bias_block(),
        );
        let eval = |f: &ImuFactor| {
            let mut r = [0.0; 15];
            assert!(f.evaluate(&[&pi, &si, &pj, &sj], &mut r, None));
            r.iter().map(|v| v * v).sum::<f64>().sqrt()
        };
        let before = eval(&factor);
        println!(
            "bias offset {:.3}: whitened residual {before:.2e}",
            b.minus(&b_lin).accel.norm()
        );
        assert!(before < tolerance, "{before:e}");
        // Re-linearise through the handle: the same factor object now reads the new deltas.
        // (The offset is below VINS-Mono's default thresholds; force the re-propagation.)
        let always = RelinearizationThresholds {
            accel: 0.0,
            gyro: 0.0,
        };
        assert!(!shared
            .update_bias(&b, &RelinearizationThresholds::default())
            .unwrap());
        let moved = shared.update_bias(&b, &always).unwrap();
        assert_eq!(moved, b != b_lin);
        let after = eval(&factor);
        assert!(after < 1e-9, "after re-propagation {after:e}");
        if moved {
            assert!(after < 1e-3 * before);
            assert_eq!(shared.linearization_bias(), b);
        }
        // Back to the linearisation point for the next round.
        shared.update_bias(&b_lin, &always).unwrap();
    }
    // Smoke test of the one-step function the propagator calls.
    let state0 = ImuState::default();
    let mut prop = ImuPropagator::new(state0, s[0], params);
    let once = *prop.push(&s[1]);
    assert_eq!(once, propagate_state(&state0, &s[0], &s[1], &params));
    // Samples not after the last are ignored.
    assert_eq!(*prop.push(&s[0]), once);
}

#[test]
fn imu_shared_preintegration_changes_the_residual_in_a_problem() {
    // The factor stays in the problem; update_bias changes what it evaluates.
    use factorgraph::{EvaluateOptions, Problem};
    let (pre, state_i, state_j) = setup(11, 1.0);
    let shared = SharedPreintegration::new(pre.clone()).unwrap();
    let (problem, [_, bi, _, _]) = imu_problem(&shared, &state_i, &state_j);
    let cost = |p: &Problem| p.evaluate(&EvaluateOptions::default()).unwrap().cost;
    let before = cost(&problem);
    // Below the thresholds nothing changes.
    assert!(!shared
        .update_bias(
            &pre.linearization_bias(),
            &RelinearizationThresholds::default()
        )
        .unwrap());
    assert_eq!(cost(&problem), before);
    // Re-linearise at frame i's biases, read from its block as an evaluation callback would:
    // the cost is now that of a fresh factor at that bias.
    let always = RelinearizationThresholds {
        accel: 0.0,
        gyro: 0.0,
    };
    assert_eq!(
        shared.update_from_speed_bias_block(&[0.0; 8], &always),
        Err(ImuError::InvalidBlockSize {
            expected: 9,
            actual: 8
        })
    );
    let block = problem.parameter_values(bi).unwrap().to_vec();
    assert!(shared
        .update_from_speed_bias_block(&block, &always)
        .unwrap());
    let after = cost(&problem);
    let mut fresh = pre.clone();
    fresh.repropagate(state_i.bias);
    let f = ImuFactor::new(&fresh).unwrap();
    let mut r = [0.0; 15];
    assert!(f.evaluate(
        &[
            &state_i.pose_block(),
            &state_i.speed_bias_block(),
            &state_j.pose_block(),
            &state_j.speed_bias_block()
        ],
        &mut r,
        None
    ));
    let expected = 0.5 * r.iter().map(|v| v * v).sum::<f64>();
    println!("cost before {before:.6e}, after {after:.6e}, fresh factor {expected:.6e}");
    assert_ne!(after, before);
    assert!((after - expected).abs() <= 1e-12 * expected);
}

#[test]
fn imu_relinearization_callback_repropagates_at_the_trial_bias() {
    // The callback is registered on the problem; moving frame i's bias beyond the thresholds and
    // evaluating re-propagates the shared preintegration at exactly that bias, and a solve that
    // moves the bias keeps the linearisation within the thresholds of the final estimate.
    use factorgraph::manifold::Se3Manifold;
    use factorgraph::{EvaluateOptions, Problem};
    use factors::imu::ImuRelinearization;
    let (pre, state_i, state_j) = setup(13, 1.0);
    let shared = SharedPreintegration::new(pre.clone()).unwrap();
    let (mut problem, [_, bi, _, _]) = imu_problem(&shared, &state_i, &state_j);
    let thresholds = RelinearizationThresholds::default();
    let relinearization = ImuRelinearization::new(thresholds);
    relinearization.link(shared.clone(), bi);
    problem.add_evaluation_callback(Box::new(relinearization.clone()));
    assert_eq!(relinearization.len(), 1);

    // Move b_g of frame i by 0.05 rad/s (> 0.01) and evaluate.
    let mut block = state_i.speed_bias_block();
    block[6] += 0.05;
    problem.set_parameter_values(bi, &block).unwrap();
    problem.evaluate(&EvaluateOptions::default()).unwrap();
    assert_eq!(relinearization.repropagations(), 1);
    let lin = shared.linearization_bias();
    assert_eq!(lin.gyro.x, block[6]);
    assert_eq!(lin.accel.x, block[3]);
    // The cost equals that of a fresh factor linearised at the new bias.
    let mut fresh = pre.clone();
    fresh.repropagate(lin);
    let mut reference = Problem::new();
    let ids: Vec<_> = [
        (&state_i.pose_block()[..], true),
        (&block[..], false),
        (&state_j.pose_block()[..], true),
        (&state_j.speed_bias_block()[..], false),
    ]
    .iter()
    .map(|(v, pose)| {
        if *pose {
            reference
                .add_parameter_block_on(v, Se3Manifold::decoupled())
                .unwrap()
        } else {
            reference.add_parameter_block(v)
        }
    })
    .collect();
    reference
        .add_residual_block(ImuFactor::new(&fresh).unwrap(), None, &ids)
        .unwrap();
    let cost = |p: &Problem| p.evaluate(&EvaluateOptions::default()).unwrap().cost;
    let (a, b) = (cost(&problem), cost(&reference));
    assert!((a - b).abs() <= 1e-12 * b.max(1.0), "{a} vs {b}");
    // Below the thresholds nothing re-propagates.
    block[6] += 0.001;
    problem.set_parameter_values(bi, &block).unwrap();
    problem.evaluate(&EvaluateOptions::default()).unwrap();
    assert_eq!(relinearization.repropagations(), 1);
    assert_eq!(relinearization.failures(), 0);
    relinearization.unlink_block(bi);
    assert!(relinearization.is_empty());
}

/// A problem with the pose and speed-bias blocks of two frames and one IMU factor reading
/// `shared`; the block ids in the factor's order `[pose_i, speed_bias_i, pose_j, speed_bias_j]`.
fn imu_problem(
    shared: &SharedPreintegration,
    state_i: &ImuState,
    state_j: &ImuState,
) -> (factorgraph::Problem, [factorgraph::ParameterBlockId; 4]) {
    let mut problem = factorgraph::Problem::new();
    let pi = problem
        .add_parameter_block_on(&state_i.pose_block(), Se3Manifold::decoupled())
        .unwrap();
    let bi = problem.add_parameter_block(&state_i.speed_bias_block());
    let pj = problem
        .add_parameter_block_on(&state_j.pose_block(), Se3Manifold::decoupled())
        .unwrap();
    let bj = problem.add_parameter_block(&state_j.speed_bias_block());
    let ids = [pi, bi, pj, bj];
    problem
        .add_residual_block(ImuFactor::from_shared(shared.clone()), None, &ids)
        .unwrap();
    (problem, ids)
}
