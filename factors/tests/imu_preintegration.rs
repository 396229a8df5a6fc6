//! Preintegration against an analytic trajectory: noise-free deltas, Monte-Carlo covariance,
//! first-order bias correction against re-propagation.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use factorgraph::lie::log_so3;
use factors::imu::{
    ImuNoise, ImuPreintegration, ImuSample, Matrix15, Vector15, DEFAULT_GRAVITY, O_BA, O_BG, O_P,
    O_R, O_V,
};
use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// A smooth trajectory excited in all axes: position, velocity, acceleration, attitude
/// (ZYX Euler) and body angular rate, all analytic.
struct Trajectory;

impl Trajectory {
    fn p_v_a(&self, t: f64) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
        let (w1, w2, w3) = (0.6, 1.2, 0.9);
        let p = Vector3::new(
            2.0 * (w1 * t).sin(),
            1.0 * (w2 * t).sin(),
            0.5 * (w3 * t).sin(),
        );
        let v = Vector3::new(
            2.0 * w1 * (w1 * t).cos(),
            w2 * (w2 * t).cos(),
            0.5 * w3 * (w3 * t).cos(),
        );
        let a = Vector3::new(
            -2.0 * w1 * w1 * (w1 * t).sin(),
            -w2 * w2 * (w2 * t).sin(),
            -0.5 * w3 * w3 * (w3 * t).sin(),
        );
        (p, v, a)
    }
    /// (roll, pitch, yaw) and their rates.
    fn euler(&self, t: f64) -> ([f64; 3], [f64; 3]) {
        let amp = [0.3, 0.2, 0.8];
        let freq = [1.1, 0.9, 0.5];
        let phase = [0.0, 0.5, 1.0];
        let mut e = [0.0; 3];
        let mut d = [0.0; 3];
        for k in 0..3 {
            e[k] = amp[k] * (freq[k] * t + phase[k]).sin();
            d[k] = amp[k] * freq[k] * (freq[k] * t + phase[k]).cos();
        }
        (e, d)
    }
    fn q(&self, t: f64) -> UnitQuaternion<f64> {
        let (e, _) = self.euler(t);
        UnitQuaternion::from_euler_angles(e[0], e[1], e[2])
    }
    fn omega_b(&self, t: f64) -> Vector3<f64> {
        let ([phi, theta, _], [dphi, dtheta, dpsi]) = self.euler(t);
        Vector3::new(
            dphi - dpsi * theta.sin(),
            dtheta * phi.cos() + dpsi * phi.sin() * theta.cos(),
            -dtheta * phi.sin() + dpsi * phi.cos() * theta.cos(),
        )
    }
    fn sample(&self, t: f64) -> ImuSample {
        let (_, _, a) = self.p_v_a(t);
        ImuSample::new(
            t,
            self.q(t).inverse() * (a - DEFAULT_GRAVITY),
            self.omega_b(t),
        )
    }
}

fn true_deltas(
    tr: &Trajectory,
    ti: f64,
    tj: f64,
) -> (Vector3<f64>, Vector3<f64>, UnitQuaternion<f64>) {
    let (pi, vi, _) = tr.p_v_a(ti);
    let (pj, vj, _) = tr.p_v_a(tj);
    let qi = tr.q(ti);
    let t = tj - ti;
    let g = DEFAULT_GRAVITY;
    (
        qi.inverse() * (pj - pi - vi * t - 0.5 * g * t * t),
        qi.inverse() * (vj - vi - g * t),
        qi.inverse() * tr.q(tj),
    )
}

fn samples(tr: &Trajectory, t0: f64, n: usize, dt: f64) -> Vec<ImuSample> {
    (0..=n).map(|k| tr.sample(t0 + dt * k as f64)).collect()
}

#[test]
fn imu_omega_matches_attitude_derivative() {
    // The analytic body rate is the derivative of the attitude (guards the test trajectory).
    let tr = Trajectory;
    for t in [0.0, 0.7, 2.3] {
        let h = 1e-5;
        let numeric = log_so3(&(tr.q(t - h).inverse() * tr.q(t + h))) / (2.0 * h);
        assert!((numeric - tr.omega_b(t)).norm() < 1e-8);
    }
}

#[test]
fn imu_noise_free_deltas_match_ground_truth() {
    let tr = Trajectory;
    let mut worst: f64 = 0.0;
    for k in 0..20 {
        let t0 = 0.37 * k as f64;
        let s = samples(&tr, t0, 20, 0.005); // 0.1 s at 200 Hz
        let pre = ImuPreintegration::from_samples(
            &s,
            Vector3::zeros(),
            Vector3::zeros(),
            ImuNoise::euroc(),
        )
        .unwrap();
        let (alpha, beta, gamma) = true_deltas(&tr, t0, t0 + 0.1);
        let e = [
            (pre.delta_position() - alpha).norm(),
            (pre.delta_velocity() - beta).norm(),
            pre.delta_rotation().angle_to(&gamma),
        ];
        worst = worst.max(e[0]).max(e[1]).max(e[2]);
        assert!((pre.sum_dt() - 0.1).abs() < 1e-12);
    }
    println!("noise-free 0.1 s deltas: worst error {worst:.2e}");
    assert!(worst < 1e-6, "worst {worst:e}");
}

/// Error state "estimate − truth" of a noisy preintegration: the deltas relative to the noise-free
/// ones, the biases as the constant linearisation value (0) minus the drifted true bias.
fn error_state(
    noisy: &ImuPreintegration,
    clean: &ImuPreintegration,
    dba: Vector3<f64>,
    dbg: Vector3<f64>,
) -> Vector15 {
    let mut e = Vector15::zeros();
    e.fixed_rows_mut::<3>(O_P)
        .copy_from(&(noisy.delta_position() - clean.delta_position()));
    e.fixed_rows_mut::<3>(O_R).copy_from(&log_so3(
        &(clean.delta_rotation().inverse() * noisy.delta_rotation()),
    ));
    e.fixed_rows_mut::<3>(O_V)
        .copy_from(&(noisy.delta_velocity() - clean.delta_velocity()));
    e.fixed_rows_mut::<3>(O_BA).copy_from(&(-dba));
    e.fixed_rows_mut::<3>(O_BG).copy_from(&(-dbg));
    e
}

fn normal3(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    Vector3::new(
        StandardNormal.sample(rng),
        StandardNormal.sample(rng),
        StandardNormal.sample(rng),
    )
}

#[test]
fn imu_covariance_matches_monte_carlo() {
    let tr = Trajectory;
    let dt = 0.005;
    let n = 20;
    let noise = ImuNoise::euroc();
    let clean_samples = samples(&tr, 1.3, n, dt);
    let clean =
        ImuPreintegration::from_samples(&clean_samples, Vector3::zeros(), Vector3::zeros(), noise)
            .unwrap();
    let p = *clean.covariance();
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let runs = 4000;
    let mut sum = Matrix15::zeros();
    let (sa, sg) = (
        noise.discrete_accel_sigma(dt),
        noise.discrete_gyro_sigma(dt),
    );
    let (wa, wg) = (
        noise.discrete_accel_bias_step(dt),
        noise.discrete_gyro_bias_step(dt),
    );
    for _ in 0..runs {
        let mut ba = Vector3::zeros();
        let mut bg = Vector3::zeros();
        let mut noisy = Vec::with_capacity(n + 1);
        for (k, s) in clean_samples.iter().enumerate() {
            if k > 0 {
                ba += normal3(&mut rng) * wa;
                bg += normal3(&mut rng) * wg;
            }
            noisy.push(ImuSample::new(
                s.t,
                s.accel + ba + normal3(&mut rng) * sa,
                s.gyro + bg + normal3(&mut rng) * sg,
            ));
        }
        let pre =
            ImuPreintegration::from_samples(&noisy, Vector3::zeros(), Vector3::zeros(), noise)
                .unwrap();
        let e = error_state(&pre, &clean, ba, bg);
        sum += e * e.transpose();
    }
    let mc = sum / runs as f64;
    let mut worst: f64 = 0.0;
    for i in 0..15 {
        let rel = mc[(i, i)] / p[(i, i)] - 1.0;
        worst = worst.max(rel.abs());
    }
    // Whitened: E[eᵀ P⁻¹ e] = tr(P⁻¹ Σ_mc) should be 15.
    let Some(p_inv) = p.try_inverse() else {
        panic!("P invertible")
    };
    let trace = (p_inv * mc).trace();
    println!(
        "Monte-Carlo ({runs} runs): worst diagonal deviation {:.1} %, tr(P⁻¹Σ) = {trace:.2}",
        100.0 * worst
    );
    assert!(worst < 0.10, "worst relative diagonal deviation {worst}");
    assert!((trace / 15.0 - 1.0).abs() < 0.10, "trace {trace}");
    // Correlation blocks (e.g. position–velocity) agree too.
    let rho = |m: &Matrix15, i: usize, j: usize| m[(i, j)] / (m[(i, i)] * m[(j, j)]).sqrt();
    for (i, j) in [(O_P, O_V), (O_P + 1, O_V + 1), (O_R, O_BG), (O_V, O_BA)] {
        let (a, b) = (rho(&mc, i, j), rho(&p, i, j));
        println!("ρ({i},{j}): Monte-Carlo {a:.3}, model {b:.3}");
        assert!((a - b).abs() < 0.1, "ρ({i},{j})");
    }
}

#[test]
fn imu_bias_correction_is_first_order() {
    let tr = Trajectory;
    let s = samples(&tr, 0.8, 40, 0.005); // 0.2 s
    let ba0 = Vector3::new(0.05, -0.03, 0.02);
    let bg0 = Vector3::new(0.004, 0.002, -0.003);
    let pre = ImuPreintegration::from_samples(&s, ba0, bg0, ImuNoise::euroc()).unwrap();
    let dir_a = Vector3::new(1.0, -0.5, 0.8);
    let dir_g = Vector3::new(-0.3, 0.7, 0.5);
    let mut errors = Vec::new();
    for h in [0.2, 0.1, 0.05, 0.025] {
        let (ba, bg) = (ba0 + dir_a * h, bg0 + dir_g * (0.1 * h));
        let c = pre.corrected(&ba, &bg);
        let mut re = pre.clone();
        re.repropagate(ba, bg);
        let e = (c.alpha - re.delta_position()).norm()
            + (c.beta - re.delta_velocity()).norm()
            + c.gamma.angle_to(&re.delta_rotation());
        // The first-order correction is far better than no correction.
        let uncorrected = (pre.delta_velocity() - re.delta_velocity()).norm();
        assert!(e < 0.05 * uncorrected);
        errors.push(e);
    }
    let ratios: Vec<f64> = errors.windows(2).map(|w| w[1] / w[0]).collect();
    println!("bias-correction errors {errors:.3?}, ratios {ratios:.3?}");
    for r in &ratios {
        assert!(
            (0.2..0.3).contains(r),
            "halving the bias step must quarter the error: {ratios:?}"
        );
    }
}

#[test]
fn imu_update_linearization_repropagates_past_threshold() {
    let tr = Trajectory;
    let s = samples(&tr, 0.2, 20, 0.005);
    let mut pre =
        ImuPreintegration::from_samples(&s, Vector3::zeros(), Vector3::zeros(), ImuNoise::euroc())
            .unwrap();
    let small = Vector3::new(1e-4, 0.0, 0.0);
    assert!(!pre.update_linearization(small, Vector3::zeros(), 1e-3, 1e-4));
    assert_eq!(pre.linearized_bias_accel(), Vector3::zeros());
    let big = Vector3::new(0.0, 0.0, 1e-3);
    assert!(pre.update_linearization(small, big, 1e-3, 1e-4));
    assert_eq!(pre.linearized_bias_gyro(), big);
    let fresh = ImuPreintegration::from_samples(&s, small, big, ImuNoise::euroc()).unwrap();
    assert!((pre.delta_position() - fresh.delta_position()).norm() < 1e-15);
    assert_eq!(pre.covariance(), fresh.covariance());
    // The Jacobian starts as I and its bias blocks keep their identity.
    let j = pre.jacobian();
    assert_eq!(
        j.fixed_view::<3, 3>(O_BA, O_BA).into_owned(),
        Matrix3::identity()
    );
}

#[test]
fn imu_between_interpolates_end_points() {
    let tr = Trajectory;
    let s = samples(&tr, 0.0, 100, 0.005);
    let pre = ImuPreintegration::between(
        &s,
        0.0123,
        0.1123,
        Vector3::zeros(),
        Vector3::zeros(),
        ImuNoise::euroc(),
    )
    .unwrap();
    assert!((pre.sum_dt() - 0.1).abs() < 1e-12);
    let (alpha, beta, gamma) = true_deltas(&tr, 0.0123, 0.1123);
    // Interpolated end points are less exact than samples, still close.
    assert!((pre.delta_position() - alpha).norm() < 1e-5);
    assert!((pre.delta_velocity() - beta).norm() < 1e-4);
    assert!(pre.delta_rotation().angle_to(&gamma) < 1e-5);
    assert!(ImuPreintegration::between(
        &s,
        0.4,
        0.6,
        Vector3::zeros(),
        Vector3::zeros(),
        ImuNoise::euroc()
    )
    .is_err());
}
