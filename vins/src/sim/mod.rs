//! A deterministic visual-inertial simulator: a smooth ground-truth trajectory, IMU samples with
//! white noise and bias random walk, a landmark field and pinhole observations tracked over
//! frames. Its output is a [`Sequence`], the same type the EuRoC reader returns, and it can be
//! written in the EuRoC layout with [`write_euroc`](crate::dataset::write_euroc).
//!
//! ```
//! use vins::sim::{simulate, SimConfig};
//! let data = simulate(&SimConfig { duration: 1.0, ..Default::default() });
//! assert_eq!(data.sequence.imu.len(), 201);
//! assert_eq!(data.sequence.frames.len(), 21);
//! ```

mod imu;
mod replay;
mod trajectory;

pub use imu::ImuSynthesizer;
pub use replay::{
    interpolate_ground_truth, replay_euroc, ReplayConfig, ReplayData, ReplayError, ReplayTrack,
};
pub use trajectory::{FigureEight, TrajectoryPoint};

use std::collections::HashMap;

use factorgraph::lie::Se3;
use factors::imu::{ImuNoise, DEFAULT_GRAVITY};
use factors::vision::PinholeCamera;
use nalgebra::{UnitQuaternion, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::dataset::{
    CameraCalibration, CameraFrame, FeatureObservation, GroundTruthState, Sequence,
};

/// Simulator settings. `Default` gives a 20 s figure-eight, a 200 Hz IMU with EuRoC noise, a
/// 20 Hz 752×480 camera with 1 px noise and a EuRoC-like extrinsic.
#[derive(Debug, Clone, PartialEq)]
pub struct SimConfig {
    /// Seed of every random draw.
    pub seed: u64,
    /// Length (s).
    pub duration: f64,
    /// IMU rate (Hz).
    pub imu_rate: f64,
    /// Camera rate (Hz); `imu_rate / camera_rate` must be an integer (images at IMU samples).
    pub camera_rate: f64,
    /// IMU noise densities; [`SimConfig::noise_free`] zeroes them.
    pub imu_noise: ImuNoise,
    /// Initial accelerometer bias.
    pub initial_bias_accel: Vector3<f64>,
    /// Initial gyroscope bias.
    pub initial_bias_gyro: Vector3<f64>,
    /// Gravity in the world frame.
    pub gravity: Vector3<f64>,
    /// The trajectory.
    pub trajectory: FigureEight,
    /// Camera intrinsics.
    pub camera: PinholeCamera,
    /// Image `[width, height]` (px).
    pub resolution: [u32; 2],
    /// Pixel noise standard deviation (px).
    pub pixel_sigma: f64,
    /// Camera-to-body extrinsic `T_bc`.
    pub t_bc: Se3,
    /// Number of landmarks, placed on a cylinder around the trajectory.
    pub num_landmarks: usize,
    /// Radius of the landmark cylinder (m) (points jittered by ±1 m).
    pub landmark_radius: f64,
    /// Height range of the landmarks `[z_min, z_max]` (m).
    pub landmark_height: [f64; 2],
    /// Largest distance at which a landmark is observed (m).
    pub max_range: f64,
    /// Absolute time (ns) of `t = 0` in written datasets.
    pub time_origin_ns: i64,
}

impl Default for SimConfig {
    fn default() -> Self {
        // Camera z along body x, camera x along −body y (forward-looking), slightly rotated.
        let r_bc = UnitQuaternion::from_matrix(&nalgebra::Matrix3::new(
            0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0,
        )) * UnitQuaternion::from_scaled_axis(Vector3::new(0.01, -0.02, 0.015));
        Self {
            seed: 1,
            duration: 20.0,
            imu_rate: 200.0,
            camera_rate: 20.0,
            imu_noise: ImuNoise::euroc(),
            initial_bias_accel: Vector3::new(0.05, -0.04, 0.08),
            initial_bias_gyro: Vector3::new(0.003, -0.002, 0.004),
            gravity: DEFAULT_GRAVITY,
            trajectory: FigureEight::default(),
            camera: PinholeCamera::new(460.0, 460.0, 376.0, 240.0),
            resolution: [752, 480],
            pixel_sigma: 1.0,
            t_bc: Se3::new(r_bc, Vector3::new(0.05, -0.03, 0.01)),
            num_landmarks: 1500,
            landmark_radius: 8.0,
            landmark_height: [-1.0, 4.0],
            max_range: 20.0,
            time_origin_ns: 1_600_000_000_000_000_000,
        }
    }
}

impl SimConfig {
    /// The estimator configuration matching this simulation: its extrinsic, focal length and
    /// gravity, its pixel noise (at least 0.5 px), its IMU noise densities inflated ×2 (the
    /// margin the estimator's tests use) and a 1 s solver budget (results independent of the
    /// machine's load).
    pub fn estimator_config(&self) -> crate::estimator::EstimatorConfig {
        crate::estimator::EstimatorConfig {
            t_bc: self.t_bc,
            focal_length: self.camera.focal_length(),
            pixel_sigma: self.pixel_sigma.max(0.5),
            imu_noise: Some(self.imu_noise.scaled(2.0)),
            g_norm: -self.gravity.z,
            max_solver_time: 1.0,
            ..Default::default()
        }
    }

    /// The same configuration without IMU noise, bias random walk or pixel noise.
    pub fn noise_free(&self) -> Self {
        Self {
            imu_noise: ImuNoise {
                accel_noise_density: 0.0,
                gyro_noise_density: 0.0,
                accel_random_walk: 0.0,
                gyro_random_walk: 0.0,
            },
            pixel_sigma: 0.0,
            ..self.clone()
        }
    }
}

/// The simulator's output: the sequence (as a runner sees it) and the truth behind it.
#[derive(Debug, Clone, PartialEq)]
pub struct SimData {
    /// IMU, ground truth at every IMU sample, image times and feature tracks, calibration.
    pub sequence: Sequence,
    /// Landmark positions in the world; the feature id is the index.
    pub landmarks: Vec<Vector3<f64>>,
}

impl SimData {
    /// The ground-truth state at time `t` (the nearest IMU sample).
    pub fn ground_truth_at(&self, t: f64) -> Option<&GroundTruthState> {
        let gt = &self.sequence.ground_truth;
        let i = gt.partition_point(|g| g.t < t);
        [i.checked_sub(1), Some(i)]
            .into_iter()
            .flatten()
            .filter_map(|k| gt.get(k))
            .min_by(|a, b| (a.t - t).abs().total_cmp(&(b.t - t).abs()))
    }
}

/// Runs the simulation (deterministic for `config.seed`).
///
/// IMU model at sample `k` ([`ImuSynthesizer`], `Δt = 1/imu_rate`): `a_k = R_wbᵀ(a_w − g_w) + b_a,k + n_a`,
/// `ω_k = ω_b + b_g,k + n_g`, `n ~ N(0, σ²/Δt)`, `b_{k+1} = b_k + N(0, σ_w² Δt)`.
/// Images at every `imu_rate/camera_rate`-th sample: each landmark in front of the camera, inside
/// the image and within `max_range` is observed at its projection plus `N(0, σ_px²)` noise.
pub fn simulate(config: &SimConfig) -> SimData {
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let landmarks = make_landmarks(config, &mut rng);
    let mut imu_model = ImuSynthesizer::new(
        &config.imu_noise,
        config.imu_rate,
        config.initial_bias_accel,
        config.initial_bias_gyro,
        config.gravity,
    );
    let n = (config.duration * config.imu_rate).round() as usize;
    let stride = ((config.imu_rate / config.camera_rate).round() as usize).max(1);
    let mut imu = Vec::with_capacity(n + 1);
    let mut ground_truth = Vec::with_capacity(n + 1);
    let mut frames = Vec::new();
    let mut frame_times = Vec::new();
    let mut previous: HashMap<u64, Vector3<f64>> = HashMap::new();
    let mut previous_t = 0.0;
    for k in 0..=n {
        let t = k as f64 * imu_model.dt();
        let x = config.trajectory.at(t);
        let (sample, truth) = imu_model.sample(k, &x, &mut rng);
        imu.push(sample);
        ground_truth.push(truth);
        if k % stride == 0 {
            let frame = observe(
                config,
                &x,
                t,
                &landmarks,
                &previous,
                t - previous_t,
                &mut rng,
            );
            previous = frame
                .observations
                .iter()
                .map(|o| (o.feature_id, o.point))
                .collect();
            previous_t = t;
            frame_times.push(t);
            frames.push(frame);
        }
    }
    SimData {
        sequence: Sequence {
            time_origin_ns: config.time_origin_ns,
            imu,
            ground_truth,
            frame_times,
            frames,
            camera: Some(CameraCalibration {
                camera: config.camera,
                distortion: [0.0; 4],
                resolution: config.resolution,
                t_bc: config.t_bc,
                rate_hz: config.camera_rate,
            }),
            imu_noise: Some(config.imu_noise),
        },
        landmarks,
    }
}

fn make_landmarks(config: &SimConfig, rng: &mut ChaCha8Rng) -> Vec<Vector3<f64>> {
    let c = config.trajectory.center;
    (0..config.num_landmarks)
        .map(|_| {
            let phi = rng.random_range(0.0..std::f64::consts::TAU);
            let r = config.landmark_radius + rng.random_range(-1.0..1.0);
            let z = rng.random_range(config.landmark_height[0]..config.landmark_height[1]);
            Vector3::new(c.x + r * phi.cos(), c.y + r * phi.sin(), z)
        })
        .collect()
}

fn observe(
    config: &SimConfig,
    x: &TrajectoryPoint,
    t: f64,
    landmarks: &[Vector3<f64>],
    previous: &HashMap<u64, Vector3<f64>>,
    frame_dt: f64,
    rng: &mut ChaCha8Rng,
) -> CameraFrame {
    let t_wc = Se3::new(x.q_wb, x.p_wb) * config.t_bc;
    let [w, h] = config.resolution;
    let mut observations = Vec::new();
    for (id, p_w) in landmarks.iter().enumerate() {
        let p_c = t_wc.inverse_transform_point(p_w);
        if p_c.z < 0.2 || p_c.norm() > config.max_range {
            continue;
        }
        let Some(uv) = config.camera.project(&p_c) else {
            continue;
        };
        let noise = Vector2::new(StandardNormal.sample(rng), StandardNormal.sample(rng));
        let uv = uv + noise * config.pixel_sigma;
        if !(uv.x >= 0.0 && uv.y >= 0.0 && uv.x < f64::from(w) && uv.y < f64::from(h)) {
            continue;
        }
        let id = id as u64;
        let point = config.camera.unproject(&uv);
        let velocity = match previous.get(&id) {
            Some(p) if frame_dt > 0.0 => (point - p).xy() / frame_dt,
            _ => Vector2::zeros(),
        };
        observations.push(FeatureObservation {
            feature_id: id,
            uv,
            point,
            velocity,
        });
    }
    CameraFrame { t, observations }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests;
