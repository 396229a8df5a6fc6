//! Real data: the IMU factor evaluated at EuRoC V1_01_easy ground truth.
//!
//! The recorded IMU stream (145 s, 200 Hz) is preintegrated between ground-truth states 0.1 s
//! apart (the vicon2gt ground truth carries velocities and biases), linearised at the
//! ground-truth biases, and the whitened residual's squared norm is collected — with the
//! dataset's noise densities, with VINS-Mono's inflated values (converted so that this crate's
//! discretisation reproduces VINS-Mono's covariance exactly), and with VINS-Mono's numbers read
//! as continuous densities. For consistent noise the mean is 15 (χ² with 15 degrees of freedom).
//! Skips when `../shared/data/vio` is absent.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};

use factorgraph::CostFunction;
use factors::imu::{ImuFactor, ImuNoise, ImuPreintegration, ImuSample, ImuState, DEFAULT_GRAVITY};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

fn dataset_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/vio/euroc_V1_01_easy_micro/mav0")
}

/// Rows of a EuRoC CSV: timestamp [ns] and the remaining numbers.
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

struct Stats {
    mean: f64,
    median: f64,
    p10: f64,
    p90: f64,
    p99: f64,
    parts: [f64; 5],
}

fn stats(mut chi2: Vec<f64>, parts: [f64; 5]) -> Stats {
    chi2.sort_by(|a, b| a.total_cmp(b));
    let n = chi2.len();
    let at = |q: f64| chi2[((n - 1) as f64 * q).round() as usize];
    Stats {
        mean: chi2.iter().sum::<f64>() / n as f64,
        median: at(0.5),
        p10: at(0.1),
        p90: at(0.9),
        p99: at(0.99),
        parts: parts.map(|p| p / n as f64),
    }
}

fn evaluate(imu: &[ImuSample], gt: &[(f64, ImuState)], noise: ImuNoise) -> Stats {
    let mut chi2 = Vec::new();
    let mut parts = [0.0; 5];
    for k in (0..gt.len() - 2).step_by(2) {
        let ((ti, si), (tj, sj)) = (gt[k], gt[k + 2]);
        let pre =
            ImuPreintegration::between(imu, ti, tj, si.bias_accel, si.bias_gyro, noise).unwrap();
        let factor = ImuFactor::new(&pre, DEFAULT_GRAVITY).unwrap();
        let (pi, bi, pj, bj) = (
            si.pose_block(),
            si.speed_bias_block(),
            sj.pose_block(),
            sj.speed_bias_block(),
        );
        let mut r = [0.0; 15];
        assert!(factor.evaluate(&[&pi, &bi, &pj, &bj], &mut r, None));
        chi2.push(r.iter().map(|v| v * v).sum());
        // Per-block contribution of the *unwhitened* residual whitened by the block's own
        // marginal standard deviations, for diagnosis.
        let raw = pre.residual(&si, &sj, &DEFAULT_GRAVITY);
        let cov = pre.covariance();
        for b in 0..5 {
            parts[b] += (0..3)
                .map(|c| raw[3 * b + c].powi(2) / cov[(3 * b + c, 3 * b + c)])
                .sum::<f64>();
        }
    }
    stats(chi2, parts)
}

#[test]
fn imu_euroc_v1_01_whitened_residual_at_ground_truth() {
    let dir = dataset_dir();
    if !dir.join("imu0/data.csv").exists() {
        eprintln!("skipping: EuRoC data not found at {}", dir.display());
        return;
    }
    let imu_rows = read_csv(&dir.join("imu0/data.csv"));
    let gt_rows = read_csv(&dir.join("state_groundtruth_estimate0/data.csv"));
    let t0 = imu_rows[0].0;
    let sec = |t: i64| (t - t0) as f64 * 1e-9;
    let imu: Vec<ImuSample> = imu_rows
        .iter()
        .map(|(t, v)| {
            ImuSample::new(
                sec(*t),
                Vector3::new(v[3], v[4], v[5]),
                Vector3::new(v[0], v[1], v[2]),
            )
        })
        .collect();
    let last_imu = imu[imu.len() - 1].t;
    // GT columns: p (3), q (w, x, y, z), v (3), b_g (3), b_a (3).
    let gt: Vec<(f64, ImuState)> = gt_rows
        .iter()
        .map(|(t, v)| {
            (
                sec(*t),
                ImuState {
                    p_wb: Vector3::new(v[0], v[1], v[2]),
                    q_wb: UnitQuaternion::from_quaternion(Quaternion::new(v[3], v[4], v[5], v[6])),
                    v_wb: Vector3::new(v[7], v[8], v[9]),
                    bias_gyro: Vector3::new(v[10], v[11], v[12]),
                    bias_accel: Vector3::new(v[13], v[14], v[15]),
                },
            )
        })
        .filter(|(t, _)| *t >= 0.0 && *t <= last_imu)
        .collect();
    assert!(gt.len() > 2000);

    let dataset = ImuNoise::euroc();
    let vins = ImuNoise::from_vins_mono(0.08, 0.004, 0.00004, 2.0e-6, 0.005);
    let vins_as_density = ImuNoise {
        accel_noise_density: 0.08,
        gyro_noise_density: 0.004,
        accel_random_walk: 0.00004,
        gyro_random_walk: 2.0e-6,
    };
    let mut results = Vec::new();
    for (name, noise) in [
        ("dataset densities", dataset),
        ("VINS-Mono (exact)", vins),
        ("VINS-Mono as densities", vins_as_density),
    ] {
        let s = evaluate(&imu, &gt, noise);
        println!(
            "{name:24} n={} mean {:9.2} median {:8.2} p10 {:8.2} p90 {:9.2} p99 {:10.2} | per-block mean (p, θ, v, ba, bg, marginal) {:.2?}",
            gt.len() / 2 - 1,
            s.mean, s.median, s.p10, s.p90, s.p99, s.parts
        );
        results.push(s);
    }
    // Bounds around the measured figures (deterministic data; see the report).
    // Dataset densities: mean ≈ 109, median ≈ 96, i.e. ~7× χ²₁₅ — the white-noise budget of the
    // ADIS16448 (σ_θ ≈ 5e-5 rad over 0.1 s) is below what the ground truth and rotor vibration
    // leave in the motion residual.
    let (d, v, c) = (&results[0], &results[1], &results[2]);
    assert!(
        d.mean > 50.0 && d.mean < 250.0,
        "dataset densities: mean {}",
        d.mean
    );
    assert!(
        d.median > 40.0 && d.median < 200.0,
        "dataset densities: median {}",
        d.median
    );
    // VINS-Mono's inflated white noise shrinks the motion part (p, θ, v) …
    for b in 0..3 {
        assert!(
            v.parts[b] < d.parts[b] && c.parts[b] < v.parts[b],
            "block {b}"
        );
    }
    assert!(c.parts[0] + c.parts[1] + c.parts[2] < 1.0);
    // … but its bias random walk (ACC_W²·Δt² per step) is ~1000× below the dataset's, so the
    // ground-truth bias changes dominate the whitened residual.
    assert!(v.mean > 1e5 && v.parts[3] > 0.99 * v.mean, "{}", v.mean);
    assert!(c.mean > 1e3 && c.parts[3] > 0.9 * c.mean, "{}", c.mean);
}
