//! IMU synthesis along a trajectory: the one home of the simulator's sensor model, used by
//! [`crate::sim::simulate`] and [`crate::render::synthesize_sequence`].

use factorgraph::lie::Se3;
use factors::imu::{ImuBias, ImuNoise, ImuSample, ImuState, Timestamp};
use nalgebra::Vector3;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use super::TrajectoryPoint;
use crate::dataset::GroundTruthState;

/// Draws IMU samples at a fixed rate from trajectory states, with white noise and a bias
/// random walk. At sample `k` (`Δt = 1/rate`, time `t_k = k Δt`):
///
/// ```text
/// b_k = b_{k−1} + N(0, σ_w² Δt)            (k > 0; accelerometer and gyroscope)
/// a_k = R_wbᵀ (a_w − g_w) + b_a,k + N(0, σ_a² / Δt)
/// ω_k = ω_b + b_g,k + N(0, σ_g² / Δt)
/// ```
///
/// The draws per sample are always in this order (bias steps, accelerometer, gyroscope), so a
/// caller that interleaves other draws from the same generator stays deterministic.
#[derive(Debug, Clone, PartialEq)]
pub struct ImuSynthesizer {
    dt: f64,
    gravity: Vector3<f64>,
    sigma_accel: f64,
    sigma_gyro: f64,
    walk_accel: f64,
    walk_gyro: f64,
    bias_accel: Vector3<f64>,
    bias_gyro: Vector3<f64>,
}

fn normal3(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    Vector3::new(
        StandardNormal.sample(rng),
        StandardNormal.sample(rng),
        StandardNormal.sample(rng),
    )
}

impl ImuSynthesizer {
    /// A synthesiser at `rate` (Hz) with the noise densities `noise`, starting biases and the
    /// world gravity `g_w` (m/s²).
    pub fn new(
        noise: &ImuNoise,
        rate: f64,
        bias_accel: Vector3<f64>,
        bias_gyro: Vector3<f64>,
        gravity: Vector3<f64>,
    ) -> Self {
        let dt = 1.0 / rate;
        Self {
            dt,
            gravity,
            sigma_accel: noise.discrete_accel_sigma(dt),
            sigma_gyro: noise.discrete_gyro_sigma(dt),
            walk_accel: noise.discrete_accel_bias_step(dt),
            walk_gyro: noise.discrete_gyro_bias_step(dt),
            bias_accel,
            bias_gyro,
        }
    }

    /// The sample period `Δt` (s).
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Sample `k` at `t_k = k Δt` of the trajectory state `x` (taken at that time): the IMU
    /// reading and the ground truth (with the biases in force). Call with `k = 0, 1, 2, …`.
    pub fn sample(
        &mut self,
        k: usize,
        x: &TrajectoryPoint,
        rng: &mut ChaCha8Rng,
    ) -> (ImuSample, GroundTruthState) {
        let t = k as f64 * self.dt;
        if k > 0 {
            self.bias_accel += normal3(rng) * self.walk_accel;
            self.bias_gyro += normal3(rng) * self.walk_gyro;
        }
        let accel = x.q_wb.inverse() * (x.a_w - self.gravity)
            + self.bias_accel
            + normal3(rng) * self.sigma_accel;
        let gyro = x.omega_b + self.bias_gyro + normal3(rng) * self.sigma_gyro;
        (
            ImuSample {
                time: Timestamp::from_seconds(t),
                accel,
                gyro,
            },
            GroundTruthState {
                t,
                state: ImuState::new(
                    Se3::new(x.q_wb, x.p_wb),
                    x.v_wb,
                    ImuBias {
                        accel: self.bias_accel,
                        gyro: self.bias_gyro,
                    },
                ),
            },
        )
    }
}
