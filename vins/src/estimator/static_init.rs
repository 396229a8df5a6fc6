//! Stationary detection and initialisation from a static IMU span (beyond VINS-Mono, which only
//! waits for motion).
//!
//! At rest the accelerometer measures the specific force `a = R_wbᵀ(0 − g_w) + b_a + n_a`, i.e.
//! `+g` along the body's "up", and the gyroscope measures `ω = b_g + n_g`. Over a static span of
//! `N` samples:
//!
//! ```text
//! ā = mean(a_k),   b_g = mean(ω_k),   g_b = −g ā/|ā|  (gravity in the body frame)
//! q_wb = Rz(−ψ) · q_tilt,   q_tilt = the smallest rotation with q_tilt ā/|ā| = +z,
//!        ψ = yaw(q_tilt)    (the yaw is unobservable and set to zero, as VINS-Mono does)
//! ```
//!
//! The accelerometer bias is not separable from the tilt here (a bias `b_a` tilts the estimate by
//! about `|b_a⊥| / g` rad) and is left to the window optimisation.
//!
//! The span counts as static when the standard deviations of the accelerometer and the gyroscope
//! ([`imu_excitation`], [`gyro_excitation`]) are below the limits of [`StaticOptions`] and `|ā|` is
//! within `gravity_norm_tolerance` of `g`. The standard deviations are those of the measurements
//! **averaged over blocks of [`EXCITATION_BLOCK`] seconds** (the 20 Hz frame period): VINS-Mono's
//! excitation is the spread of `Δv/Δt` between frames, and the raw 200 Hz samples of a multicopter
//! carry rotor vibration (EuRoC V1_01 at rest: 0.70 m/s² raw, far less averaged) that says nothing
//! about motion.

use factorgraph::lie::rpy_from_quaternion;
use factors::imu::ImuSample;
use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::InitializationError;

/// Limits of [`static_initialization_with`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct StaticOptions {
    /// Largest accelerometer standard deviation ([`imu_excitation`], m/s²) of a static span. The
    /// default 0.25 m/s² is VINS-Mono's excitation threshold, loose enough for a multicopter
    /// sitting with its rotors spinning.
    pub max_accel_std: f64,
    /// Largest gyroscope standard deviation ([`gyro_excitation`], rad/s) of a static span
    /// (default 0.02 rad/s, about 1°/s).
    pub max_gyro_std: f64,
    /// Largest `||ā| − g|` (m/s²).
    pub gravity_norm_tolerance: f64,
    /// Minimum number of samples.
    pub min_samples: usize,
}

impl Default for StaticOptions {
    fn default() -> Self {
        Self {
            max_accel_std: 0.25,
            max_gyro_std: 0.02,
            gravity_norm_tolerance: 0.5,
            min_samples: 20,
        }
    }
}

impl From<&super::EstimatorConfig> for StaticOptions {
    fn from(config: &super::EstimatorConfig) -> Self {
        Self {
            max_accel_std: config.min_excitation,
            ..Self::default()
        }
    }
}

/// The result of a static initialisation (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StaticInitialization {
    /// Orientation of the body, gravity on `−z` of the world, yaw zero.
    pub q_wb: UnitQuaternion<f64>,
    /// Gyroscope bias: the mean angular rate (rad/s).
    pub bias_gyro: Vector3<f64>,
    /// Gravity in the body frame (m/s², norm `g`).
    pub gravity_b: Vector3<f64>,
    /// Accelerometer standard deviation of the span ([`imu_excitation`], m/s²).
    pub accel_std: f64,
    /// Gyroscope standard deviation of the span ([`gyro_excitation`], rad/s).
    pub gyro_std: f64,
    /// Number of samples used.
    pub num_samples: usize,
}

/// Length (s) of the blocks the samples are averaged over before the standard deviations of
/// [`imu_excitation`] and [`gyro_excitation`] (the 20 Hz frame period).
pub const EXCITATION_BLOCK: f64 = 0.05;

/// The means of `value(sample)` over consecutive blocks of [`EXCITATION_BLOCK`] seconds (a span
/// shorter than one block gives one block).
fn block_means(
    samples: &[ImuSample],
    value: impl Fn(&ImuSample) -> Vector3<f64>,
) -> Vec<Vector3<f64>> {
    let Some(first) = samples.first() else {
        return Vec::new();
    };
    let mut means = Vec::new();
    let (mut sum, mut count, mut block) = (Vector3::zeros(), 0usize, 0i64);
    for s in samples {
        let b = (s.time.seconds_since(first.time) / EXCITATION_BLOCK).floor() as i64;
        if b != block && count > 0 {
            means.push(sum / count as f64);
            (sum, count) = (Vector3::zeros(), 0);
        }
        block = b;
        sum += value(s);
        count += 1;
    }
    if count > 0 {
        means.push(sum / count as f64);
    }
    means
}

fn mean_and_std(values: impl Iterator<Item = Vector3<f64>> + Clone) -> (Vector3<f64>, f64) {
    let n = values.clone().count();
    if n == 0 {
        return (Vector3::zeros(), 0.0);
    }
    let mean = values.clone().sum::<Vector3<f64>>() / n as f64;
    let var = values.map(|v| (v - mean).norm_squared()).sum::<f64>() / n as f64;
    (mean, var.sqrt())
}

/// The IMU excitation of a span: the standard deviation `√(mean_j |ā_j − ā|²)` (m/s²; 0 for an
/// empty span) of the accelerometer averaged over blocks `j` of [`EXCITATION_BLOCK`] seconds. It
/// grows with linear acceleration and with rotation (gravity turns in the body frame); compare
/// with [`EstimatorConfig::min_excitation`](super::EstimatorConfig::min_excitation).
pub fn imu_excitation(samples: &[ImuSample]) -> f64 {
    let means = block_means(samples, |s| s.accel);
    mean_and_std(means.iter().copied()).1
}

/// The standard deviation of the gyroscope averaged over blocks of [`EXCITATION_BLOCK`] seconds,
/// `√(mean_j |ω̄_j − ω̄|²)` (rad/s).
pub fn gyro_excitation(samples: &[ImuSample]) -> f64 {
    let means = block_means(samples, |s| s.gyro);
    mean_and_std(means.iter().copied()).1
}

/// [`static_initialization_with`] with the default [`StaticOptions`].
pub fn static_initialization(
    samples: &[ImuSample],
    g_norm: f64,
) -> Result<StaticInitialization, InitializationError> {
    static_initialization_with(samples, g_norm, &StaticOptions::default())
}

/// Gravity direction, zero yaw and gyroscope bias from a static IMU span (module docs).
///
/// Errors: too few or non-finite samples ([`InitializationError::InvalidInput`]), a moving span
/// ([`InitializationError::NotStatic`]), a mean specific force whose norm is not `g`
/// ([`InitializationError::StaticGravityMismatch`]).
pub fn static_initialization_with(
    samples: &[ImuSample],
    g_norm: f64,
    options: &StaticOptions,
) -> Result<StaticInitialization, InitializationError> {
    if samples.len() < options.min_samples.max(2) {
        return Err(InitializationError::InvalidInput(format!(
            "a static initialisation needs at least {} IMU samples, got {}",
            options.min_samples.max(2),
            samples.len()
        )));
    }
    if !samples
        .iter()
        .all(|s| s.accel.iter().chain(s.gyro.iter()).all(|v| v.is_finite()))
    {
        return Err(InitializationError::InvalidInput(
            "non-finite IMU sample in the static span".into(),
        ));
    }
    let accel_mean = samples.iter().map(|s| s.accel).sum::<Vector3<f64>>() / samples.len() as f64;
    let gyro_mean = samples.iter().map(|s| s.gyro).sum::<Vector3<f64>>() / samples.len() as f64;
    let (accel_std, gyro_std) = (imu_excitation(samples), gyro_excitation(samples));
    if !(accel_std <= options.max_accel_std && gyro_std <= options.max_gyro_std) {
        return Err(InitializationError::NotStatic {
            accel_std,
            gyro_std,
            max_accel_std: options.max_accel_std,
            max_gyro_std: options.max_gyro_std,
        });
    }
    let norm = accel_mean.norm();
    if !((norm - g_norm).abs() <= options.gravity_norm_tolerance) {
        return Err(InitializationError::StaticGravityMismatch {
            norm,
            expected: g_norm,
        });
    }
    let up_b = accel_mean / norm;
    let tilt = UnitQuaternion::rotation_between(&up_b, &Vector3::z()).unwrap_or_else(|| {
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
    });
    let (_, _, yaw) = rpy_from_quaternion(&tilt);
    let q_wb = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -yaw) * tilt;
    Ok(StaticInitialization {
        q_wb,
        bias_gyro: gyro_mean,
        gravity_b: -up_b * g_norm,
        accel_std,
        gyro_std,
        num_samples: samples.len(),
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::sim::{simulate, FigureEight, SimConfig};
    use factorgraph::lie::quaternion_from_rpy;
    use factors::imu::{ImuNoise, Timestamp};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// A static IMU at attitude `q_wb` with EuRoC-like noise.
    fn static_samples(q_wb: &UnitQuaternion<f64>, b_g: Vector3<f64>, n: usize) -> Vec<ImuSample> {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let noise = ImuNoise::euroc();
        let dt = 0.005;
        let (sa, sg) = (
            noise.discrete_accel_sigma(dt),
            noise.discrete_gyro_sigma(dt),
        );
        let g_w = Vector3::new(0.0, 0.0, -9.81);
        (0..n)
            .map(|k| ImuSample {
                time: Timestamp::from_seconds(k as f64 * dt),
                accel: q_wb.inverse() * (-g_w)
                    + factorgraph::testing::gaussian_vector3(&mut rng, sa),
                gyro: b_g + factorgraph::testing::gaussian_vector3(&mut rng, sg),
            })
            .collect()
    }

    #[test]
    fn static_simulated_imu_gives_roll_pitch_and_gyro_bias() {
        let q_true = quaternion_from_rpy(0.2, -0.35, 1.3);
        let b_g = Vector3::new(0.003, -0.02, 0.015);
        let samples = static_samples(&q_true, b_g, 400);
        let s = static_initialization(&samples, 9.81).unwrap();
        let (r, p, y) = rpy_from_quaternion(&s.q_wb);
        let (rt, pt, _) = rpy_from_quaternion(&q_true);
        println!(
            "static (simulated): roll error {:.4} deg, pitch error {:.4} deg, b_g error {:.2e} rad/s",
            (r - rt).to_degrees(),
            (p - pt).to_degrees(),
            (s.bias_gyro - b_g).norm()
        );
        assert!(y.abs() < 1e-12);
        assert!((r - rt).abs().to_degrees() < 0.05 && (p - pt).abs().to_degrees() < 0.05);
        assert!((s.bias_gyro - b_g).norm() < 1e-3);
        assert!((s.q_wb * s.gravity_b - Vector3::new(0.0, 0.0, -9.81)).norm() < 1e-9);
        assert!(imu_excitation(&samples) < 0.1);
    }

    #[test]
    fn moving_span_is_rejected_with_an_actionable_error() {
        let data = simulate(&SimConfig {
            duration: 2.0,
            trajectory: FigureEight::default(),
            ..SimConfig::default()
        });
        let err = static_initialization(&data.sequence.imu, 9.81).unwrap_err();
        assert!(
            matches!(err, InitializationError::NotStatic { .. }),
            "{err}"
        );
        assert!(err.to_string().contains("wait for a static period"));
        assert!(imu_excitation(&data.sequence.imu) > 0.25);
        assert!(static_initialization(&data.sequence.imu[..3], 9.81).is_err());
    }

    #[test]
    #[cfg_attr(not(shared_data), ignore = "needs ../shared/data")]
    fn static_start_of_euroc_v1_01_matches_ground_truth() {
        let root = factorgraph::testing::shared_data("vio/euroc_V1_01_easy_micro");
        let seq = crate::dataset::read_euroc(&root).unwrap();
        // The first 4 s are static (the MAV sits on the ground, rotors spinning).
        let span: Vec<ImuSample> = seq
            .imu
            .iter()
            .filter(|s| s.time.as_seconds() < 4.0)
            .copied()
            .collect();
        let s = static_initialization(&span, 9.81).unwrap();
        let gt = &seq.ground_truth[0].state;
        let (r, p, _) = rpy_from_quaternion(&s.q_wb);
        let (rt, pt, _) = rpy_from_quaternion(&gt.t_wb.rotation);
        let bg_err = s.bias_gyro - gt.bias.gyro;
        // Tilt error: the angle between the estimated and the true "up" in the body frame
        // (independent of yaw), and the same with the GT accelerometer bias removed first.
        let up_true = gt.t_wb.rotation.inverse() * Vector3::z();
        let tilt = (s.q_wb.inverse() * Vector3::z())
            .angle(&up_true)
            .to_degrees();
        let mean_a = span.iter().map(|x| x.accel).sum::<Vector3<f64>>() / span.len() as f64;
        let tilt_ba = (mean_a - gt.bias.accel).angle(&up_true).to_degrees();
        println!(
            "static (EuRoC V1_01, first 4 s, {} samples, accel std {:.3} m/s², gyro std {:.4} rad/s \
             over {EXCITATION_BLOCK} s blocks; raw accel std {:.3}):\n  \
             b_g = {:.5?} vs GT {:.5?} (error {:.2e} rad/s)\n  \
             roll {:.3} vs GT {:.3} deg, pitch {:.3} vs GT {:.3} deg; tilt error {tilt:.3} deg \
             ({tilt_ba:.3} deg with the GT accelerometer bias removed)",
            s.num_samples,
            s.accel_std,
            s.gyro_std,
            mean_and_std(span.iter().map(|x| x.accel)).1,
            s.bias_gyro.as_slice(),
            gt.bias.gyro.as_slice(),
            bg_err.norm(),
            r.to_degrees(),
            rt.to_degrees(),
            p.to_degrees(),
            pt.to_degrees()
        );
        assert!(bg_err.norm() < 2e-3, "gyro bias error {}", bg_err.norm());
        assert!(tilt < 2.0, "tilt error {tilt} deg");
        // A moving span of the same sequence is rejected.
        let moving: Vec<ImuSample> = seq
            .imu
            .iter()
            .filter(|x| (20.0..24.0).contains(&x.time.as_seconds()))
            .copied()
            .collect();
        let err = static_initialization(&moving, 9.81).unwrap_err();
        println!("  moving span 20–24 s: {err}");
        assert!(matches!(err, InitializationError::NotStatic { .. }));
    }
}
