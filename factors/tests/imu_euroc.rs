//! Real data: the IMU preintegration and factor on EuRoC V1_01_easy, against its ground truth.
//!
//! The recorded IMU stream (145 s, 200 Hz) is used with EuRoC's absolute nanosecond timestamps
//! as they are. It is preintegrated between ground-truth states 0.1 s apart (the vicon2gt
//! ground truth carries velocities and biases), linearised at the ground-truth biases, and the
//! whitened residual's squared norm is tested against χ² quantiles — with the dataset's noise
//! densities and with VINS-Mono's (converted so that this crate's discretisation reproduces
//! VINS-Mono's covariance exactly). Separately, 1-s deltas are compared with the ground truth (the
//! numbers `benchmarks/peers/gtsam_imu.py` prints for GTSAM) and the rotation bias correction is
//! checked on the real motion.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;

use factorgraph::lie::{exp_so3, Se3};
use factorgraph::stats::chi2_quantile;
use factorgraph::testing::shared_data;
use factorgraph::CostFunction;
use factors::imu::{
    ImuBias, ImuFactor, ImuNoise, ImuPreintegration, ImuSample, ImuState, PreintegrationParams,
    Timestamp, DEFAULT_GRAVITY,
};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

const MAV: &str = "vio/euroc_V1_01_easy_micro/mav0";

/// Rows of a EuRoC CSV: timestamp (ns) and the remaining numbers.
fn read_csv(path: &Path) -> Vec<(i64, Vec<f64>)> {
    let text = std::fs::read_to_string(path).unwrap();
    text.lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .map(|l| {
            let mut it = l.split(',').map(str::trim);
            let t: i64 = it.next().unwrap().parse().unwrap();
            (t, it.map(|v| v.parse().unwrap()).collect())
        })
        .collect()
}

/// IMU samples (absolute timestamps) and ground-truth states inside the IMU's time span.
fn load() -> (Vec<ImuSample>, Vec<(Timestamp, ImuState)>) {
    let imu: Vec<ImuSample> = read_csv(&shared_data(&format!("{MAV}/imu0/data.csv")))
        .iter()
        .map(|(t, v)| ImuSample {
            time: Timestamp::from_nanos(*t),
            accel: Vector3::new(v[3], v[4], v[5]),
            gyro: Vector3::new(v[0], v[1], v[2]),
        })
        .collect();
    let (first, last) = (imu[0].time, imu[imu.len() - 1].time);
    // GT columns: p (3), q (w, x, y, z), v (3), b_g (3), b_a (3).
    let gt = read_csv(&shared_data(&format!(
        "{MAV}/state_groundtruth_estimate0/data.csv"
    )))
    .iter()
    .map(|(t, v)| {
        (
            Timestamp::from_nanos(*t),
            ImuState::new(
                Se3::new(
                    UnitQuaternion::from_quaternion(Quaternion::new(v[3], v[4], v[5], v[6])),
                    Vector3::new(v[0], v[1], v[2]),
                ),
                Vector3::new(v[7], v[8], v[9]),
                ImuBias {
                    accel: Vector3::new(v[13], v[14], v[15]),
                    gyro: Vector3::new(v[10], v[11], v[12]),
                },
            ),
        )
    })
    .filter(|(t, _)| *t >= first && *t <= last)
    .collect();
    (imu, gt)
}

/// χ² statistics of one noise setting over intervals `step` ground-truth samples apart: the
/// whole 15-dimensional residual, its motion part `[p, θ, v]` (9 dof, whitened by the 9×9
/// marginal) and its bias part (6 dof).
struct Chi2 {
    full: Vec<f64>,
    motion: Vec<f64>,
    bias: Vec<f64>,
}

fn chi2_at_ground_truth(imu: &[ImuSample], gt: &[(Timestamp, ImuState)], noise: ImuNoise) -> Chi2 {
    let params = PreintegrationParams::with_noise(noise);
    let mut out = Chi2 {
        full: Vec::new(),
        motion: Vec::new(),
        bias: Vec::new(),
    };
    for k in (0..gt.len() - 2).step_by(2) {
        let ((ti, si), (tj, sj)) = (gt[k], gt[k + 2]);
        let pre = ImuPreintegration::between(imu, ti, tj, si.bias, params).unwrap();
        let factor = ImuFactor::new(&pre).unwrap();
        let (pi, bi, pj, bj) = (
            si.pose_block(),
            si.speed_bias_block(),
            sj.pose_block(),
            sj.speed_bias_block(),
        );
        let mut r = [0.0; 15];
        assert!(factor.evaluate(&[&pi, &bi, &pj, &bj], &mut r, None));
        out.full.push(r.iter().map(|v| v * v).sum());
        let raw = pre.residual(&si, &sj);
        let cov = pre.covariance();
        let whiten = |o: usize, n: usize| -> f64 {
            let c = cov.view((o, o), (n, n)).into_owned();
            let x = raw.rows(o, n).into_owned();
            (x.transpose() * c.try_inverse().unwrap() * &x)[(0, 0)]
        };
        out.motion.push(whiten(0, 9));
        out.bias.push(whiten(9, 6));
    }
    out
}

fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[s.len() / 2]
}

/// The fraction of `v` above `x`.
fn fraction_above(v: &[f64], x: f64) -> f64 {
    v.iter().filter(|c| **c > x).count() as f64 / v.len() as f64
}

#[test]
#[cfg_attr(not(shared_data), ignore = "needs ../shared/data")]
fn imu_euroc_v1_01_whitened_residual_at_ground_truth() {
    let (imu, gt) = load();
    assert!(gt.len() > 2000);
    let dataset = chi2_at_ground_truth(&imu, &gt, ImuNoise::euroc());
    let vins = chi2_at_ground_truth(
        &imu,
        &gt,
        ImuNoise::from_vins_mono(0.08, 0.004, 0.00004, 2.0e-6, 0.005),
    );
    let n = dataset.full.len();
    for (name, c) in [("dataset densities", &dataset), ("VINS-Mono", &vins)] {
        println!(
            "{name:18} n={n}: median χ² full {:9.2} (χ²₁₅ median {:.2}), motion {:9.3} (χ²₉ {:.2}), bias {:9.3} (χ²₆ {:.2})",
            median(&c.full),
            chi2_quantile(15, 0.5),
            median(&c.motion),
            chi2_quantile(9, 0.5),
            median(&c.bias),
            chi2_quantile(6, 0.5),
        );
    }
    // Every window below is a χ² quantile or a binomial bound on a fraction of the N ≈ 1450
    // intervals: the standard deviation of a fraction p is √(p(1−p)/N) ≤ 1.3 %.
    //
    // 1. The dataset's white-noise densities (the ADIS16448's datasheet budget) under-state what
    //    the ground truth and rotor vibration leave in the motion residual: most intervals fail a
    //    0.1 % χ²₉ test on their own. (A consistent model would have 0.1 % of them above.)
    let q999_9 = chi2_quantile(9, 0.999);
    let rejected = fraction_above(&dataset.motion, q999_9);
    println!(
        "dataset densities: {:.1} % of intervals above χ²₉(0.999) = {q999_9:.2}",
        100.0 * rejected
    );
    assert!(rejected > 0.5, "{rejected}");
    // 2. VINS-Mono's inflated white noise shrinks the motion residual but still does not cover
    //    it at 0.1 s: most intervals lie above the χ²₉ median (a consistent model: half).
    let q50_9 = chi2_quantile(9, 0.5);
    let sigma_half = (0.25 / n as f64).sqrt();
    let above_median = fraction_above(&vins.motion, q50_9);
    println!(
        "VINS-Mono: {:.1} % of intervals above χ²₉(0.5) = {q50_9:.2}",
        100.0 * above_median
    );
    assert!(above_median > 0.5 + 3.0 * sigma_half, "{above_median}");
    assert!(median(&vins.motion) < median(&dataset.motion));
    // 3. VINS-Mono's bias random walk (ACC_W²·Δt² per step) is ~1000× below the dataset's: the
    //    ground-truth bias changes fail a 0.1 % χ²₆ test in every interval; with the dataset's
    //    random walk most pass it (not all: vicon2gt's bias estimate moves in steps).
    let q999_6 = chi2_quantile(6, 0.999);
    let (vins_bias, dataset_bias) = (
        fraction_above(&vins.bias, q999_6),
        fraction_above(&dataset.bias, q999_6),
    );
    println!(
        "bias part above χ²₆(0.999) = {q999_6:.2}: VINS-Mono {:.1} %, dataset {:.1} %",
        100.0 * vins_bias,
        100.0 * dataset_bias
    );
    let dataset_bias_median = fraction_above(&dataset.bias, chi2_quantile(6, 0.5));
    println!(
        "dataset bias part above the χ²₆ median: {:.1} %",
        100.0 * dataset_bias_median
    );
    assert!(vins_bias > 0.5, "{vins_bias}");
    assert!(dataset_bias < 0.5, "{dataset_bias}");
    // 4. The misfit of the dataset densities is one scale, stable over the sequence: a single
    //    inflation factor k² (the median of the even intervals over the χ²₉ median) makes the
    //    odd intervals' motion residual pass the χ² median test — the fraction of them above
    //    k²·χ²₉(0.5) is 50 % ± 3σ.
    let even: Vec<f64> = dataset.motion.iter().step_by(2).copied().collect();
    let odd: Vec<f64> = dataset.motion.iter().skip(1).step_by(2).copied().collect();
    let k2 = median(&even) / chi2_quantile(9, 0.5);
    let above = fraction_above(&odd, k2 * chi2_quantile(9, 0.5));
    let sigma = (0.25 / odd.len() as f64).sqrt();
    println!(
        "inflation k² = {k2:.1} (k = {:.2}) from the even intervals; odd intervals above the scaled χ²₉ median: {:.1} % (±{:.1} %)",
        k2.sqrt(),
        100.0 * above,
        300.0 * sigma
    );
    assert!((above - 0.5).abs() < 3.0 * sigma, "{above}");
}

#[test]
#[cfg_attr(not(shared_data), ignore = "needs ../shared/data")]
fn imu_euroc_deltas_against_ground_truth() {
    // 1-s windows between ground-truth states, linearised at the ground-truth biases: the same
    // windows and statistics as `benchmarks/peers/gtsam_imu.py` (GTSAM's numbers there).
    let (imu, gt) = load();
    let params = PreintegrationParams::default();
    let g = DEFAULT_GRAVITY;
    let (mut e_theta, mut e_p, mut e_v) = (Vec::new(), Vec::new(), Vec::new());
    for k in (0..gt.len() - 20).step_by(20).take(100) {
        let ((ti, si), (tj, sj)) = (gt[k], gt[k + 20]);
        let pre = ImuPreintegration::between(&imu, ti, tj, si.bias, params).unwrap();
        let t = pre.sum_dt();
        let alpha = si.t_wb.rotation.inverse()
            * (sj.t_wb.translation - si.t_wb.translation - si.v_wb * t - 0.5 * g * t * t);
        let beta = si.t_wb.rotation.inverse() * (sj.v_wb - si.v_wb - g * t);
        let gamma = si.t_wb.rotation.inverse() * sj.t_wb.rotation;
        e_theta.push(pre.delta_rotation().angle_to(&gamma));
        e_p.push((pre.delta_position() - alpha).norm());
        e_v.push((pre.delta_velocity() - beta).norm());
    }
    let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
    println!(
        "{} 1-s windows: RMS error against ground truth θ {:.3e} rad, p {:.3e} m, v {:.3e} m/s",
        e_p.len(),
        rms(&e_theta),
        rms(&e_p),
        rms(&e_v)
    );
    assert_eq!(e_p.len(), 100);
    // Sanity bounds only (a wrong frame or sign gives errors of 0.1–10 over 1 s): the ground
    // truth itself is accurate to about 1e-3 rad and 1e-2 m/s over a second.
    assert!(rms(&e_theta) < 1e-2 && rms(&e_v) < 0.2 && rms(&e_p) < 0.1);
}

#[test]
#[cfg_attr(not(shared_data), ignore = "needs ../shared/data")]
fn imu_euroc_rotation_bias_correction() {
    // A 0.08 rad/s gyro-bias change over 1 s of the real motion, against re-propagation: the
    // tangent-coordinate correction against the right-multiplied `γ ⊗ Exp(J δb_g)`.
    let (imu, gt) = load();
    let params = PreintegrationParams::default();
    let mut ratios = Vec::new();
    let (mut e_tangent, mut e_right) = (Vec::new(), Vec::new());
    for (n, k) in (0..gt.len() - 20).step_by(40).take(50).enumerate() {
        let ((ti, si), (tj, _)) = (gt[k], gt[k + 20]);
        let pre = ImuPreintegration::between(&imu, ti, tj, si.bias, params).unwrap();
        let dir = [
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::new(0.0, 1.0, 0.0),
            Vector3::new(0.0, 0.0, 1.0),
            Vector3::new(1.0, 1.0, -1.0).normalize(),
        ][n % 4];
        let b = ImuBias {
            accel: si.bias.accel,
            gyro: si.bias.gyro + dir * 0.08,
        };
        let mut re = pre.clone();
        re.repropagate(b);
        let d = pre.delta();
        let tangent = d.bias_corrected(&b).gamma.angle_to(&re.delta_rotation());
        let phi = d.jacobians.gamma_gyro * (b.gyro - si.bias.gyro);
        let right = (d.gamma * exp_so3(&phi)).angle_to(&re.delta_rotation());
        ratios.push(right / tangent);
        e_tangent.push(tangent);
        e_right.push(right);
    }
    println!(
        "{} windows: median error tangent {:.2e} rad, right-multiplied {:.2e} rad; median ratio {:.1}",
        ratios.len(),
        median(&e_tangent),
        median(&e_right),
        median(&ratios)
    );
    assert!(median(&ratios) >= 3.0);
}
