//! Preintegration against an analytic trajectory and against independent formulations:
//! noise-free deltas and residuals at the truth, a Monte-Carlo covariance drawn with the
//! published EuRoC per-sample sigmas, the block-structured covariance against the dense
//! `F P Fᵀ + G Q Gᵀ`, bias Jacobians against finite differences, the exponential-map bias
//! correction against the first-order one, the sensor mounting, integer timestamps, and
//! world-frame propagation against the truth.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use factorgraph::lie::{exp_so3, hat, log_so3, right_jacobian_so3, Se3};
use factorgraph::testing::gaussian_vector3;
use factors::imu::{
    ImuBias, ImuError, ImuFactor, ImuPreintegration, ImuPropagator, ImuSample, ImuState, Matrix15,
    PreintegrationParams, RelinearizationThresholds, Timestamp, Vector15, DEFAULT_GRAVITY, O_BA,
    O_BG, O_P, O_R, O_V,
};
use nalgebra::{Matrix3, Quaternion, SMatrix, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// 200 Hz.
const DT_NS: i64 = 5_000_000;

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
    fn state(&self, t: f64, bias: &ImuBias) -> ImuState {
        let (p, v, _) = self.p_v_a(t);
        ImuState::new(Se3::new(self.q(t), p), v, *bias)
    }
    /// The body-frame sample at `t_ns` with constant biases `bias` added.
    fn sample(&self, t_ns: i64, bias: &ImuBias) -> ImuSample {
        let t = t_ns as f64 * 1e-9;
        let (_, _, a) = self.p_v_a(t);
        ImuSample {
            time: Timestamp::from_nanos(t_ns),
            accel: self.q(t).inverse() * (a - DEFAULT_GRAVITY) + bias.accel,
            gyro: self.omega_b(t) + bias.gyro,
        }
    }
}

fn ns(t: f64) -> i64 {
    (t * 1e9).round() as i64
}

fn samples_biased(tr: &Trajectory, t0: f64, n: usize, bias: &ImuBias) -> Vec<ImuSample> {
    (0..=n as i64)
        .map(|k| tr.sample(ns(t0) + DT_NS * k, bias))
        .collect()
}

fn samples(tr: &Trajectory, t0: f64, n: usize) -> Vec<ImuSample> {
    samples_biased(tr, t0, n, &ImuBias::zero())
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

fn params() -> PreintegrationParams {
    PreintegrationParams::default()
}

fn bias(accel: [f64; 3], gyro: [f64; 3]) -> ImuBias {
    ImuBias {
        accel: Vector3::from(accel),
        gyro: Vector3::from(gyro),
    }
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
        let s = samples(&tr, t0, 20); // 0.1 s at 200 Hz
        let pre = ImuPreintegration::from_samples(&s, ImuBias::zero(), params()).unwrap();
        let (alpha, beta, gamma) = true_deltas(&tr, t0, t0 + 0.1);
        let e = [
            (pre.delta_position() - alpha).norm(),
            (pre.delta_velocity() - beta).norm(),
            pre.delta_rotation().angle_to(&gamma),
        ];
        worst = worst.max(e[0]).max(e[1]).max(e[2]);
        assert!((pre.sum_dt() - 0.1).abs() < 1e-15);
    }
    println!("noise-free 0.1 s deltas: worst error {worst:.2e}");
    assert!(worst < 1e-6, "worst {worst:e}");
}

#[test]
fn imu_residual_at_the_true_states_is_the_discretisation_error() {
    // Independent of the prediction code: the states come from the analytic trajectory, the
    // samples carry a constant true bias, and the preintegration is linearised elsewhere. The
    // residual is then the midpoint discretisation error plus the second-order error of the
    // bias correction, which re-propagation at the true bias removes.
    let tr = Trajectory;
    let b_true = bias([0.05, -0.03, 0.02], [0.004, 0.002, -0.003]);
    let b_lin = bias([0.04, -0.02, 0.03], [0.003, 0.003, -0.002]);
    for k in 0..5 {
        let (ti, tj) = (0.5 + 0.9 * k as f64, 0.6 + 0.9 * k as f64);
        let s = samples_biased(&tr, ti, 20, &b_true);
        let (xi, xj) = (tr.state(ti, &b_true), tr.state(tj, &b_true));
        let mut pre = ImuPreintegration::from_samples(&s, b_lin, params()).unwrap();
        let r_lin = pre.residual(&xi, &xj);
        pre.repropagate(b_true);
        let r_true = pre.residual(&xi, &xj);
        // Midpoint errors of the noise-free test above (< 1e-6), here per block.
        assert!(r_true.norm() < 2e-6, "{r_true}");
        // The first-order correction over δb = (0.017 m/s², 0.0017 rad/s): its error is second
        // order, ~|J|·|δb|²; still well below the noise of one 0.1 s interval (1e-4..1e-3).
        assert!(r_lin.norm() < 1e-5, "{r_lin}");
        let uncorrected = {
            let mut p = pre.clone();
            p.repropagate(b_lin);
            p.delta_velocity() - pre.delta_velocity()
        };
        assert!(r_lin.norm() < 0.05 * uncorrected.norm());
        // The factor's whitened residual is S·r.
        let factor = ImuFactor::new(&pre).unwrap();
        let mut res = [0.0; 15];
        use factorgraph::CostFunction;
        assert!(factor.evaluate(
            &[
                &xi.pose_block(),
                &xi.speed_bias_block(),
                &xj.pose_block(),
                &xj.speed_bias_block()
            ],
            &mut res,
            None
        ));
        let expected = factor.sqrt_information() * r_true;
        for (a, b) in res.iter().zip(expected.iter()) {
            assert!((a - b).abs() <= 1e-12 * b.abs().max(1.0));
        }
    }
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

#[test]
fn imu_covariance_matches_monte_carlo() {
    // The noise is drawn with the published per-sample standard deviations of the EuRoC
    // ADIS16448 at 200 Hz (../shared/data/vio/REFERENCE.md: σ_g·√200 = 2.40e-3 rad/s,
    // σ_a·√200 = 2.83e-2 m/s²) and the published random-walk densities times √Δt, not with
    // the crate's own discretisation; the model uses the continuous densities.
    const SIGMA_GYRO_PER_SAMPLE: f64 = 2.40e-3;
    const SIGMA_ACCEL_PER_SAMPLE: f64 = 2.83e-2;
    let dt: f64 = 0.005;
    let walk_accel = 3.0e-3 * dt.sqrt();
    let walk_gyro = 1.9393e-5 * dt.sqrt();
    let tr = Trajectory;
    let n = 20;
    let clean_samples = samples(&tr, 1.3, n);
    let clean = ImuPreintegration::from_samples(&clean_samples, ImuBias::zero(), params()).unwrap();
    let p = clean.covariance();
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let runs = 4000;
    let mut sum = Matrix15::zeros();
    for _ in 0..runs {
        let mut ba = Vector3::zeros();
        let mut bg = Vector3::zeros();
        let mut noisy = Vec::with_capacity(n + 1);
        for (k, s) in clean_samples.iter().enumerate() {
            if k > 0 {
                ba += gaussian_vector3(&mut rng, walk_accel);
                bg += gaussian_vector3(&mut rng, walk_gyro);
            }
            noisy.push(ImuSample {
                time: s.time,
                accel: s.accel + ba + gaussian_vector3(&mut rng, SIGMA_ACCEL_PER_SAMPLE),
                gyro: s.gyro + bg + gaussian_vector3(&mut rng, SIGMA_GYRO_PER_SAMPLE),
            });
        }
        let pre = ImuPreintegration::from_samples(&noisy, ImuBias::zero(), params()).unwrap();
        let e = error_state(&pre, &clean, ba, bg);
        sum += e * e.transpose();
    }
    let mc = sum / runs as f64;
    // A sample variance of N = 4000 draws has relative standard deviation √(2/N) = 2.2 %: the
    // 10 % window is 4.5σ for each of the 15 diagonal entries.
    let mut worst: f64 = 0.0;
    for i in 0..15 {
        let rel = mc[(i, i)] / p[(i, i)] - 1.0;
        worst = worst.max(rel.abs());
    }
    // Whitened: E[eᵀ P⁻¹ e] = tr(P⁻¹ Σ_mc) = 15, with standard deviation √(2·15/N)/15 = 0.6 %
    // relative; the 5 % window is 8σ.
    let Some(p_inv) = p.try_inverse() else {
        panic!("P invertible")
    };
    let trace = (p_inv * mc).trace();
    println!(
        "Monte-Carlo ({runs} runs): worst diagonal deviation {:.1} %, tr(P⁻¹Σ) = {trace:.2}",
        100.0 * worst
    );
    assert!(worst < 0.10, "worst relative diagonal deviation {worst}");
    assert!((trace / 15.0 - 1.0).abs() < 0.05, "trace {trace}");
    // Correlations: the sample correlation's standard deviation is (1 − ρ²)/√N ≤ 1.6 %.
    let rho = |m: &Matrix15, i: usize, j: usize| m[(i, j)] / (m[(i, i)] * m[(j, j)]).sqrt();
    for (i, j) in [
        (O_P, O_V),
        (O_P + 1, O_V + 1),
        (O_R, O_BG),
        (O_V, O_BA),
        (O_P, O_BA),
    ] {
        let (a, b) = (rho(&mc, i, j), rho(&p, i, j));
        println!("ρ({i},{j}): Monte-Carlo {a:.3}, model {b:.3}");
        assert!((a - b).abs() < 0.07, "ρ({i},{j})");
    }
}

/// The dense reference: VINS-Mono's midpoint `F` (15×15) and `G` (15×18) with the exact rotation
/// terms, `P ← F P Fᵀ + G Q Gᵀ`, `J ← F J` — the formulation the block code replaces.
fn dense_reference(
    samples: &[ImuSample],
    b: &ImuBias,
    p: &PreintegrationParams,
) -> (Matrix15, Matrix15) {
    let mut cov = Matrix15::zeros();
    let mut jac = Matrix15::identity();
    let mut q0 = UnitQuaternion::identity();
    for w in samples.windows(2) {
        let (s0, s1) = (&w[0], &w[1]);
        let dt = s1.time.seconds_since(s0.time);
        let omega = 0.5 * (s0.gyro + s1.gyro) - b.gyro;
        let theta = omega * dt;
        let dq = exp_so3(&theta);
        let q1 = q0 * dq;
        let (a0b, a1b) = (s0.accel - b.accel, s1.accel - b.accel);
        let r0 = q0.to_rotation_matrix().into_inner();
        let r1 = q1.to_rotation_matrix().into_inner();
        let rs_t = dq.to_rotation_matrix().into_inner().transpose();
        let jr_dt = right_jacobian_so3(&theta) * dt;
        let (r0_a0, r1_a1) = (r0 * hat(&a0b), r1 * hat(&a1b));
        let i3 = Matrix3::identity();
        let dt2 = dt * dt;
        let da_dtheta = -0.5 * (r0_a0 + r1_a1 * rs_t);
        let da_dba = -0.5 * (r0 + r1);
        let da_dbg = 0.5 * r1_a1 * jr_dt;
        let mut f = Matrix15::identity();
        let set = |m: &mut Matrix15, r: usize, c: usize, v: Matrix3<f64>| {
            m.fixed_view_mut::<3, 3>(r, c).copy_from(&v)
        };
        set(&mut f, O_P, O_R, 0.5 * dt2 * da_dtheta);
        set(&mut f, O_P, O_V, i3 * dt);
        set(&mut f, O_P, O_BA, 0.5 * dt2 * da_dba);
        set(&mut f, O_P, O_BG, 0.5 * dt2 * da_dbg);
        set(&mut f, O_R, O_R, rs_t);
        set(&mut f, O_R, O_BG, -jr_dt);
        set(&mut f, O_V, O_R, dt * da_dtheta);
        set(&mut f, O_V, O_BA, dt * da_dba);
        set(&mut f, O_V, O_BG, dt * da_dbg);
        let mut g = SMatrix::<f64, 15, 18>::zeros();
        let dtheta_dng = 0.5 * jr_dt;
        let da_dng = -0.5 * r1_a1 * dtheta_dng;
        let mut put =
            |r: usize, c: usize, v: Matrix3<f64>| g.fixed_view_mut::<3, 3>(r, c).copy_from(&v);
        put(O_P, 0, 0.25 * dt2 * r0);
        put(O_P, 3, 0.5 * dt2 * da_dng);
        put(O_P, 6, 0.25 * dt2 * r1);
        put(O_P, 9, 0.5 * dt2 * da_dng);
        put(O_R, 3, dtheta_dng);
        put(O_R, 9, dtheta_dng);
        put(O_V, 0, 0.5 * dt * r0);
        put(O_V, 3, dt * da_dng);
        put(O_V, 6, 0.5 * dt * r1);
        put(O_V, 9, dt * da_dng);
        put(O_BA, 12, i3 * dt);
        put(O_BG, 15, i3 * dt);
        let n = &p.noise;
        let var = [
            2.0 * n.accel_noise_density.powi(2) / dt,
            2.0 * n.gyro_noise_density.powi(2) / dt,
            2.0 * n.accel_noise_density.powi(2) / dt,
            2.0 * n.gyro_noise_density.powi(2) / dt,
            n.accel_random_walk.powi(2) / dt,
            n.gyro_random_walk.powi(2) / dt,
        ];
        let mut q = SMatrix::<f64, 18, 18>::zeros();
        for (k, v) in var.iter().enumerate() {
            for c in 3 * k..3 * k + 3 {
                q[(c, c)] = *v;
            }
        }
        cov = f * cov * f.transpose() + g * q * g.transpose();
        jac = f * jac;
        q0 = UnitQuaternion::new_normalize(q1.into_inner());
    }
    (0.5 * (cov + cov.transpose()), jac)
}

#[test]
fn imu_block_covariance_matches_the_dense_formulation() {
    let tr = Trajectory;
    let b = bias([0.05, -0.03, 0.02], [0.004, 0.002, -0.003]);
    for (t0, n) in [(0.2, 20), (1.7, 200)] {
        let s = samples(&tr, t0, n);
        let pre = ImuPreintegration::from_samples(&s, b, params()).unwrap();
        let (cov, jac) = dense_reference(&s, &b, &params());
        let p = pre.covariance();
        let rel = (p - cov).abs().max() / cov.abs().max();
        // Compare entrywise against each entry's own scale (variances differ by 10⁸).
        let mut worst: f64 = 0.0;
        for i in 0..15 {
            for j in 0..15 {
                let scale = (cov[(i, i)] * cov[(j, j)]).sqrt();
                worst = worst.max((p[(i, j)] - cov[(i, j)]).abs() / scale);
            }
        }
        println!("{n} steps: block vs dense covariance, worst correlation-scaled difference {worst:.1e} (max-norm {rel:.1e})");
        assert!(worst < 1e-10, "{worst:e}");
        let d = pre.delta();
        let j = &d.jacobians;
        for (block, r, c) in [
            (j.alpha_accel, O_P, O_BA),
            (j.alpha_gyro, O_P, O_BG),
            (j.beta_accel, O_V, O_BA),
            (j.beta_gyro, O_V, O_BG),
            (j.gamma_gyro, O_R, O_BG),
        ] {
            let dense = jac.fixed_view::<3, 3>(r, c).into_owned();
            assert!((block - dense).norm() <= 1e-12 * dense.norm(), "({r}, {c})");
        }
    }
}

#[test]
fn imu_bias_jacobians_match_finite_differences_of_repropagation() {
    let tr = Trajectory;
    let s = samples(&tr, 0.8, 40);
    let b0 = bias([0.05, -0.03, 0.02], [0.004, 0.002, -0.003]);
    for mounting in [
        Se3::identity(),
        Se3::new(
            UnitQuaternion::from_scaled_axis(Vector3::new(0.3, -0.5, 1.2)),
            Vector3::new(0.05, -0.12, 0.08),
        ),
    ] {
        let p = PreintegrationParams {
            body_from_sensor: mounting,
            ..params()
        };
        let pre = ImuPreintegration::from_samples(&s, b0, p).unwrap();
        let d = pre.delta();
        let h = 1e-6;
        for k in 0..6 {
            let shifted = |sign: f64| {
                let mut b = b0;
                if k < 3 {
                    b.accel[k] += sign * h;
                } else {
                    b.gyro[k - 3] += sign * h;
                }
                let mut re = pre.clone();
                re.repropagate(b);
                re
            };
            let (plus, minus) = (shifted(1.0), shifted(-1.0));
            let d_alpha = (plus.delta_position() - minus.delta_position()) / (2.0 * h);
            let d_beta = (plus.delta_velocity() - minus.delta_velocity()) / (2.0 * h);
            let d_gamma =
                log_so3(&(minus.delta_rotation().inverse() * plus.delta_rotation())) / (2.0 * h);
            let j = &d.jacobians;
            let (ja, jb, jg) = if k < 3 {
                (
                    j.alpha_accel.column(k).into_owned(),
                    j.beta_accel.column(k).into_owned(),
                    Vector3::zeros(),
                )
            } else {
                (
                    j.alpha_gyro.column(k - 3).into_owned(),
                    j.beta_gyro.column(k - 3).into_owned(),
                    j.gamma_gyro.column(k - 3).into_owned(),
                )
            };
            assert!(
                (d_alpha - ja).norm() < 1e-7 * ja.norm().max(1e-3),
                "α column {k}"
            );
            assert!(
                (d_beta - jb).norm() < 1e-7 * jb.norm().max(1e-3),
                "β column {k}"
            );
            assert!(
                (d_gamma - jg).norm() < 1e-7 * jg.norm().max(1e-3),
                "γ column {k}"
            );
        }
    }
}

#[test]
fn imu_bias_correction_is_first_order() {
    let tr = Trajectory;
    let s = samples(&tr, 0.8, 40); // 0.2 s
    let b0 = bias([0.05, -0.03, 0.02], [0.004, 0.002, -0.003]);
    let pre = ImuPreintegration::from_samples(&s, b0, params()).unwrap();
    let delta = pre.delta();
    let dir_a = Vector3::new(1.0, -0.5, 0.8);
    let dir_g = Vector3::new(-0.3, 0.7, 0.5);
    let mut errors = Vec::new();
    for h in [0.2, 0.1, 0.05, 0.025] {
        let b = ImuBias {
            accel: b0.accel + dir_a * h,
            gyro: b0.gyro + dir_g * (0.1 * h),
        };
        let c = delta.bias_corrected(&b);
        let mut re = pre.clone();
        re.repropagate(b);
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
fn imu_rotation_bias_correction_in_tangent_coordinates() {
    // A 0.08 rad/s gyro-bias change over 1 s, against re-propagation at the new bias, for the
    // correction `Exp(Log γ + J_r⁻¹ J δb_g)` (GTSAM's tangent form, used here) and the two older
    // forms: `γ ⊗ Exp(J δb_g)` (this crate's previous form) and VINS-Mono's first-order
    // quaternion `γ ⊗ [1, ½ J δb_g]` (which also loses |φ|³/12 of angle).
    let tr = Trajectory;
    let b0 = ImuBias::zero();
    let mut worst_ratio = f64::INFINITY;
    for (k, dir) in [
        Vector3::new(1.0, 0.0, 0.0),
        Vector3::new(0.0, 1.0, 0.0),
        Vector3::new(0.0, 0.0, 1.0),
        Vector3::new(1.0, -1.0, 1.0).normalize(),
    ]
    .into_iter()
    .enumerate()
    {
        let s = samples(&tr, 0.3 + 1.1 * k as f64, 200);
        let pre = ImuPreintegration::from_samples(&s, b0, params()).unwrap();
        let b = ImuBias {
            accel: Vector3::zeros(),
            gyro: dir * 0.08,
        };
        let mut re = pre.clone();
        re.repropagate(b);
        let truth = re.delta_rotation();
        let d = pre.delta();
        let tangent = d.bias_corrected(&b).gamma;
        let phi = d.jacobians.gamma_gyro * b.gyro;
        let right = d.gamma * exp_so3(&phi);
        let quaternion = UnitQuaternion::new_normalize(
            d.gamma.into_inner() * Quaternion::new(1.0, 0.5 * phi.x, 0.5 * phi.y, 0.5 * phi.z),
        );
        let (e_tan, e_right, e_quat) = (
            tangent.angle_to(&truth),
            right.angle_to(&truth),
            quaternion.angle_to(&truth),
        );
        println!(
            "direction {k}: |Log γ| = {:.3} rad, |φ| = {:.4} rad; errors (rad): tangent {e_tan:.2e}, \
             right-multiplied {e_right:.2e}, first-order quaternion {e_quat:.2e}",
            log_so3(&d.gamma).norm(),
            phi.norm()
        );
        worst_ratio = worst_ratio.min(e_right / e_tan).min(e_quat / e_tan);
    }
    assert!(worst_ratio >= 5.0, "worst improvement {worst_ratio:.1}×");
}

#[test]
fn imu_update_linearization_repropagates_past_threshold() {
    let tr = Trajectory;
    let s = samples(&tr, 0.2, 20);
    let mut pre = ImuPreintegration::from_samples(&s, ImuBias::zero(), params()).unwrap();
    let thresholds = RelinearizationThresholds {
        accel: 1e-3,
        gyro: 1e-4,
    };
    let small = bias([1e-4, 0.0, 0.0], [0.0; 3]);
    assert!(!pre.update_linearization(&small, &thresholds));
    assert_eq!(pre.linearization_bias(), ImuBias::zero());
    let big = bias([1e-4, 0.0, 0.0], [0.0, 0.0, 1e-3]);
    assert!(pre.update_linearization(&big, &thresholds));
    assert_eq!(pre.linearization_bias(), big);
    let fresh = ImuPreintegration::from_samples(&s, big, params()).unwrap();
    assert_eq!(pre.delta_position(), fresh.delta_position());
    assert_eq!(pre.covariance(), fresh.covariance());
}

#[test]
fn imu_between_interpolates_end_points() {
    let tr = Trajectory;
    let s = samples(&tr, 0.0, 100);
    let (t0, t1) = (
        Timestamp::from_nanos(12_300_000),
        Timestamp::from_nanos(112_300_000),
    );
    let pre = ImuPreintegration::between(&s, t0, t1, ImuBias::zero(), params()).unwrap();
    assert!((pre.sum_dt() - 0.1).abs() < 1e-15);
    let (alpha, beta, gamma) = true_deltas(&tr, 0.0123, 0.1123);
    // Interpolated end points are less exact than samples, still close.
    assert!((pre.delta_position() - alpha).norm() < 1e-5);
    assert!((pre.delta_velocity() - beta).norm() < 1e-4);
    assert!(pre.delta_rotation().angle_to(&gamma) < 1e-5);
    let outside = ImuPreintegration::between(
        &s,
        Timestamp::from_nanos(400_000_000),
        Timestamp::from_nanos(600_000_000),
        ImuBias::zero(),
        params(),
    );
    assert_eq!(
        outside.err(),
        Some(ImuError::IntervalNotCovered {
            start_ns: 400_000_000,
            end_ns: 600_000_000
        })
    );
}

#[test]
fn imu_absolute_nanosecond_timestamps_need_no_origin() {
    // EuRoC's absolute timestamps (≈1.4·10¹⁸ ns) give the same preintegration as times from
    // zero: the steps are integer differences.
    let tr = Trajectory;
    let s = samples(&tr, 0.4, 40);
    let origin = 1_403_715_273_262_142_976_i64;
    let shifted: Vec<ImuSample> = s
        .iter()
        .map(|x| ImuSample {
            time: Timestamp::from_nanos(x.time.as_nanos() + origin),
            ..*x
        })
        .collect();
    let a = ImuPreintegration::from_samples(&s, ImuBias::zero(), params()).unwrap();
    let b = ImuPreintegration::from_samples(&shifted, ImuBias::zero(), params()).unwrap();
    assert_eq!(a.delta(), b.delta());
    // As f64 seconds the same times resolve only 2.4e-7 s, a 5e-5 relative error on Δt.
    let as_f64 = (origin + DT_NS) as f64 * 1e-9 - origin as f64 * 1e-9;
    assert!((as_f64 - 0.005).abs() > 1e-8);
}

#[test]
fn imu_deltas_only_mode_skips_uncertainty() {
    let tr = Trajectory;
    let s = samples(&tr, 0.4, 40);
    let b = bias([0.01, 0.0, 0.0], [0.0, 0.001, 0.0]);
    let full = ImuPreintegration::from_samples(&s, b, params()).unwrap();
    let fast = ImuPreintegration::from_samples(
        &s,
        b,
        PreintegrationParams {
            propagate_uncertainty: false,
            ..params()
        },
    )
    .unwrap();
    assert_eq!(full.delta_position(), fast.delta_position());
    assert_eq!(full.delta_velocity(), fast.delta_velocity());
    assert_eq!(full.delta_rotation(), fast.delta_rotation());
    assert_eq!(fast.covariance(), Matrix15::zeros());
    assert_eq!(
        ImuFactor::new(&fast).err(),
        Some(ImuError::UncertaintyNotPropagated)
    );
}

#[test]
fn imu_sensor_mounting_recovers_body_deltas() {
    // A sensor at T_bs on the body: it measures ω_s = R_bsᵀ ω_b and the specific force of its
    // own point without the tangential term, a_s = R_bsᵀ(a_b + ω_b × (ω_b × p_bs)); with
    // `body_from_sensor` the body deltas come out as for a body-mounted IMU.
    let tr = Trajectory;
    let r_bs = UnitQuaternion::from_scaled_axis(Vector3::new(0.4, -1.1, 0.7));
    let p_bs = Vector3::new(0.06, -0.11, 0.09);
    let body = samples(&tr, 1.1, 20);
    let sensor: Vec<ImuSample> = body
        .iter()
        .map(|s| ImuSample {
            time: s.time,
            accel: r_bs.inverse() * (s.accel + s.gyro.cross(&s.gyro.cross(&p_bs))),
            gyro: r_bs.inverse() * s.gyro,
        })
        .collect();
    let mounted = PreintegrationParams {
        body_from_sensor: Se3::new(r_bs, p_bs),
        ..params()
    };
    let a = ImuPreintegration::from_samples(&body, ImuBias::zero(), params()).unwrap();
    let b = ImuPreintegration::from_samples(&sensor, ImuBias::zero(), mounted).unwrap();
    assert!((a.delta_position() - b.delta_position()).norm() < 1e-12);
    assert!((a.delta_velocity() - b.delta_velocity()).norm() < 1e-12);
    assert!(a.delta_rotation().angle_to(&b.delta_rotation()) < 1e-12);
    // Rotation only: isotropic noise is invariant, so the motion covariance is the same; the
    // bias cross-blocks are taken w.r.t. the sensor-frame biases (right-multiplied by R_bs).
    let rotated = PreintegrationParams {
        body_from_sensor: Se3::new(r_bs, Vector3::zeros()),
        ..params()
    };
    let sensor_rot: Vec<ImuSample> = body
        .iter()
        .map(|s| ImuSample {
            time: s.time,
            accel: r_bs.inverse() * s.accel,
            gyro: r_bs.inverse() * s.gyro,
        })
        .collect();
    let c = ImuPreintegration::from_samples(&sensor_rot, ImuBias::zero(), rotated).unwrap();
    let (pa, pc) = (a.covariance(), c.covariance());
    let motion_a = pa.fixed_view::<9, 9>(0, 0).into_owned();
    let motion_c = pc.fixed_view::<9, 9>(0, 0).into_owned();
    assert!((motion_a - motion_c).norm() <= 1e-12 * motion_a.norm());
    let r = r_bs.to_rotation_matrix().into_inner();
    let cross_a = pa.fixed_view::<3, 3>(O_V, O_BG).into_owned() * r;
    let cross_c = pc.fixed_view::<3, 3>(O_V, O_BG).into_owned();
    assert!((cross_a - cross_c).norm() <= 1e-12 * cross_a.norm());
    // A sensor-frame bias b_s shows up in the body deltas as R_bs b_s.
    let b_s = bias([0.03, -0.02, 0.05], [0.002, 0.001, -0.004]);
    let sensor_biased: Vec<ImuSample> = sensor_rot
        .iter()
        .map(|s| ImuSample {
            time: s.time,
            accel: s.accel + b_s.accel,
            gyro: s.gyro + b_s.gyro,
        })
        .collect();
    let d = ImuPreintegration::from_samples(&sensor_biased, b_s, rotated).unwrap();
    assert!((d.delta_position() - c.delta_position()).norm() < 1e-12);
}

#[test]
fn imu_propagator_tracks_the_analytic_trajectory_to_second_order() {
    // World-frame propagation against the analytic truth (not against the function it calls):
    // the midpoint method's error over a fixed time shrinks ~4× when the step is halved.
    let tr = Trajectory;
    let (t0, t1) = (0.5, 1.5);
    let truth = tr.state(t1, &ImuBias::zero());
    let mut errors = Vec::new();
    for step_ns in [10_000_000_i64, 5_000_000, 2_500_000] {
        let start = tr.sample(ns(t0), &ImuBias::zero());
        let mut prop = ImuPropagator::new(tr.state(t0, &ImuBias::zero()), start, params());
        let n = ns(t1 - t0) / step_ns;
        for k in 1..=n {
            prop.push(&tr.sample(ns(t0) + k * step_ns, &ImuBias::zero()));
        }
        assert_eq!(prop.time(), Timestamp::from_nanos(ns(t1)));
        let x = prop.state();
        let e = (x.t_wb.translation - truth.t_wb.translation).norm()
            + (x.v_wb - truth.v_wb).norm()
            + x.t_wb.rotation.angle_to(&truth.t_wb.rotation);
        errors.push(e);
    }
    let ratios: Vec<f64> = errors.windows(2).map(|w| w[0] / w[1]).collect();
    let shown: Vec<String> = errors.iter().map(|e| format!("{e:.2e}")).collect();
    println!("propagation errors over 1 s: {shown:?}, ratios {ratios:.2?}");
    // 200 Hz over 1 s: a few 1e-6 (the same order as the 0.1 s preintegration bound × 10).
    assert!(errors[1] < 1e-4, "{errors:?}");
    for r in &ratios {
        assert!((3.5..4.5).contains(r), "second order: {ratios:?}");
    }
}

/// CPU time (user + system) of this process from `/proc/self/stat`, in seconds (Linux; clock
/// ticks of 10 ms, so run for seconds). Unlike wall time it does not count the time the process
/// waits for a core on a shared machine.
fn process_cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    let after = stat.rsplit_once(')')?.1;
    let fields: Vec<&str> = after.split_whitespace().collect();
    let utime: f64 = fields.get(11)?.parse().ok()?;
    let stime: f64 = fields.get(12)?.parse().ok()?;
    Some((utime + stime) / 100.0)
}

#[test]
#[ignore = "timing: run alone with --ignored --nocapture"]
fn imu_push_cpu_time_per_sample() {
    // 1-s windows (200 samples) of the analytic trajectory, preintegrated `passes` times each,
    // for the block propagation, the deltas-only mode and the dense 15×15/15×18 formulation.
    let tr = Trajectory;
    let windows: Vec<Vec<ImuSample>> = (0..20).map(|k| samples(&tr, 0.3 * k as f64, 200)).collect();
    let b = bias([0.05, -0.03, 0.02], [0.004, 0.002, -0.003]);
    let passes = 500;
    let per_sample = |f: &dyn Fn(&[ImuSample]) -> f64| {
        let start = process_cpu_seconds().unwrap();
        let mut sink = 0.0;
        for _ in 0..passes {
            for w in &windows {
                sink += f(w);
            }
        }
        let cpu = process_cpu_seconds().unwrap() - start;
        assert!(sink.is_finite());
        1e6 * cpu / (passes * windows.len() * 200) as f64
    };
    let full = per_sample(&|w| {
        ImuPreintegration::from_samples(w, b, params())
            .unwrap()
            .delta_position()
            .x
    });
    let fast_params = PreintegrationParams {
        propagate_uncertainty: false,
        ..params()
    };
    let fast = per_sample(&|w| {
        ImuPreintegration::from_samples(w, b, fast_params)
            .unwrap()
            .delta_position()
            .x
    });
    let dense = per_sample(&|w| dense_reference(w, &b, &params()).0[(0, 0)]);
    println!(
        "CPU time per sample: with covariance and bias Jacobians {full:.3} µs, deltas only {fast:.3} µs, \
         dense F P Fᵀ + G Q Gᵀ reference (covariance and Jacobian only) {dense:.3} µs"
    );
}
