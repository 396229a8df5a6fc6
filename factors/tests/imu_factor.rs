//! IMU factor: residual at consistent states, Jacobians against the gradient checker, gravity
//! as a parameter block, state propagation.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use factorgraph::manifold::{Euclidean, Se3Manifold};
use factorgraph::testing::GradientChecker;
use factorgraph::{CostFunction, Manifold};
use factors::imu::{
    propagate_state, ImuFactor, ImuGravityFactor, ImuNoise, ImuPreintegration, ImuPropagator,
    ImuSample, ImuState, DEFAULT_GRAVITY,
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
            ImuSample::new(
                t,
                a0 + Vector3::new((3.0 * t).sin(), (2.0 * t).cos(), 0.5 * t) + v3(rng, 0.05),
                w0 + Vector3::new(0.5 * t, -(4.0 * t).sin(), 0.2) + v3(rng, 0.02),
            )
        })
        .collect()
}

/// A preintegration, a start state and an end state close to its prediction.
fn setup(seed: u64, noise_scale: f64) -> (ImuPreintegration, ImuState, ImuState) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let s = samples(&mut rng, 20);
    let lin_ba = v3(&mut rng, 0.1);
    let lin_bg = v3(&mut rng, 0.01);
    let pre =
        ImuPreintegration::from_samples(&s, lin_ba, lin_bg, ImuNoise::euroc().scaled(noise_scale))
            .unwrap();
    let state_i = ImuState {
        p_wb: v3(&mut rng, 3.0),
        q_wb: UnitQuaternion::from_scaled_axis(v3(&mut rng, 2.5)),
        v_wb: v3(&mut rng, 1.0),
        bias_accel: lin_ba + v3(&mut rng, 0.02),
        bias_gyro: lin_bg + v3(&mut rng, 0.003),
    };
    let mut state_j = pre.predict(&state_i, &DEFAULT_GRAVITY);
    state_j.p_wb += v3(&mut rng, 0.01);
    state_j.q_wb *= UnitQuaternion::from_scaled_axis(v3(&mut rng, 0.01));
    state_j.v_wb += v3(&mut rng, 0.01);
    state_j.bias_accel += v3(&mut rng, 0.01);
    state_j.bias_gyro += v3(&mut rng, 0.001);
    (pre, state_i, state_j)
}

#[test]
fn imu_factor_residual_is_zero_at_prediction() {
    for seed in 0..5 {
        let (pre, state_i, _) = setup(seed, 1.0);
        let state_j = pre.predict(&state_i, &DEFAULT_GRAVITY);
        let r = pre.residual(&state_i, &state_j, &DEFAULT_GRAVITY);
        assert!(r.norm() < 1e-12, "{r}");
        let factor = ImuFactor::new(&pre, DEFAULT_GRAVITY).unwrap();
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
        let factor = ImuFactor::new(&pre, DEFAULT_GRAVITY).unwrap();
        assert_eq!(factor.tangent_sizes(), Some(&[6, 9, 6, 9][..]));
        let (pi, si, pj, sj) = (
            state_i.pose_block(),
            state_i.speed_bias_block(),
            state_j.pose_block(),
            state_j.speed_bias_block(),
        );
        let report = GradientChecker::new(&factor, &manifolds)
            .with_relative_precision(1e-6)
            .check(&[&pi, &si, &pj, &sj]);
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
        let constant = ImuFactor::new(&pre, DEFAULT_GRAVITY).unwrap();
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
    let factor = ImuFactor::new(&pre, DEFAULT_GRAVITY).unwrap();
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
    let pre0 =
        ImuPreintegration::from_samples(&s, Vector3::zeros(), Vector3::zeros(), zero).unwrap();
    assert!(ImuFactor::new(&pre0, DEFAULT_GRAVITY).is_err());
    assert!(
        ImuPreintegration::from_samples(&s[..1], Vector3::zeros(), Vector3::zeros(), zero).is_err()
    );
    let mut back = s.clone();
    back[3].t = back[2].t;
    assert!(
        ImuPreintegration::from_samples(&back, Vector3::zeros(), Vector3::zeros(), zero).is_err()
    );
}

#[test]
fn imu_propagation_matches_preintegration_prediction() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let s = samples(&mut rng, 40);
    let state0 = ImuState {
        p_wb: Vector3::new(1.0, 2.0, 3.0),
        q_wb: UnitQuaternion::from_scaled_axis(Vector3::new(0.3, -1.0, 0.5)),
        v_wb: Vector3::new(0.5, 0.0, -0.2),
        bias_accel: Vector3::new(0.02, -0.01, 0.03),
        bias_gyro: Vector3::new(0.001, 0.002, -0.003),
    };
    let mut prop = ImuPropagator::new(state0, s[0], DEFAULT_GRAVITY);
    let mut manual = state0;
    for k in 1..s.len() {
        prop.push(&s[k]);
        manual = propagate_state(&manual, &s[k - 1], &s[k], &DEFAULT_GRAVITY);
    }
    let pre =
        ImuPreintegration::from_samples(&s, state0.bias_accel, state0.bias_gyro, ImuNoise::euroc())
            .unwrap();
    let predicted = pre.predict(&state0, &DEFAULT_GRAVITY);
    let out = prop.state();
    assert!((out.p_wb - predicted.p_wb).norm() < 1e-10);
    assert!((out.v_wb - predicted.v_wb).norm() < 1e-10);
    assert!(out.q_wb.angle_to(&predicted.q_wb) < 1e-10);
    assert_eq!(*out, manual);
    assert!((prop.time() - 0.2).abs() < 1e-12);
}
